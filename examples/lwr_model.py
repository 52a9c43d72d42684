"""LWR learns a dynamics-like model from noisy samples: predictions and the local slopes a planner uses.

    python examples/lwr_model.py [--quick] [--out FILE]

What it shows: :func:`mpjax.regression.lwr.fit` (memory-based locally weighted linear
regression, thesis Ch. 4 and §8.4) fits, at every query q, a linear model to the samples
weighted by exp(−(x − q)ᵀD(x − q)). Its prediction ŷ(q) and slope J(q) (the local model's
Jacobian, what AICO's linearisation takes from a learned model) come from one chunked call
over all queries. Left: noisy samples of the pendulum's angular acceleration
θ̈ = 2 g sin θ (task ``pendulum-swingup``'s model without torque) and the LWR prediction for three
bandwidths; right: the local slope J(q) against the true derivative 2 g cos θ.

Prints the prediction's RMS error against the noise-free function and the slope's.
"""

from __future__ import annotations

import sys

import _gallery
import jax
import jax.numpy as jnp
import numpy as np

from mpjax.regression import lwr

NAME = "lwr_model"
G = 9.81


def main(argv: list[str] | None = None) -> dict[str, float]:
    args = _gallery.parse(__doc__, NAME, argv)
    n_data, n_queries = (200, 100) if args.quick else (2000, 400)
    key_x, key_noise = jax.random.split(jax.random.PRNGKey(0))
    x = jax.random.uniform(key_x, (n_data, 1), minval=-np.pi, maxval=np.pi)
    y = 2 * G * jnp.sin(x[:, 0]) + 2.0 * jax.random.normal(key_noise, (n_data,))
    q = jnp.linspace(-np.pi, np.pi, n_queries)[:, None]
    config = lwr.Config(n_inputs=1)
    fits = {bw: lwr.fit(config, lwr.default_params(config, bandwidth=bw), x, y, q) for bw in (0.05, 0.3, 1.5)}

    qs, truth, slope = np.asarray(q[:, 0]), 2 * G * np.sin(np.asarray(q[:, 0])), 2 * G * np.cos(np.asarray(q[:, 0]))
    fig, axes = _gallery.figure(2, width=5.0)
    axes[0].plot(np.asarray(x[:, 0]), np.asarray(y), ".", color="0.7", ms=3, label="noisy samples")
    axes[0].plot(qs, truth, "k--", lw=1, label="2g sin θ")
    for i, (bw, fit) in enumerate(fits.items()):
        axes[0].plot(qs, np.asarray(fit.value), f"C{i}", label=f"LWR, bandwidth {bw}")
        axes[1].plot(qs, np.asarray(fit.jacobian[:, 0]), f"C{i}", label=f"local slope J, bandwidth {bw}")
    axes[1].plot(qs, slope, "k--", lw=1, label="2g cos θ")
    axes[0].set(xlabel="θ (rad)", ylabel="θ̈ (rad/s²)", title=f"LWR prediction, N = {n_data}")
    axes[1].set(xlabel="θ (rad)", ylabel="∂θ̈/∂θ", title="local model slope (AICO's linearisation)", ylim=(-40, 40))
    for ax in axes:
        ax.legend(fontsize=8)
    _gallery.save(fig, args.out)

    best = fits[0.3]
    return _gallery.report(
        {
            "rms_error": float(np.sqrt(np.mean((np.asarray(best.value) - truth) ** 2))),
            "slope_rms_error": float(np.sqrt(np.mean((np.asarray(best.jacobian[:, 0]) - slope) ** 2))),
            "noise_std": 2.0,
        },
        args.out,
    )


if __name__ == "__main__":
    main()
    sys.exit(0)
