"""1024 independent CMA-ES runs in one compiled call: the spread of a search, not one lucky run.

    python examples/cma_1024_runs.py [--quick] [--out FILE]

What it shows: :func:`mpjax.search.base.minimize` runs a whole CMA-ES search (ask → evaluate →
tell for G generations) as one ``lax.scan``; ``jax.vmap`` over the runs' keys gives R
independent searches in one call. On the 10-D Rosenbrock function (from x₀ = 0, σ₀ = 0.5)
the figure shows the median and the 10–90 % band of the best cost per generation over all R
runs, and where the runs end: most reach the global optimum f = 0, a few stall at Rosenbrock's
local minimum near x₁ = −1 (f ≈ 3.99), which one run alone would never reveal.

Prints the fraction of runs that reach f < 1e-6, the median final cost, and the runs' rate.
"""

from __future__ import annotations

import sys
import time

import _gallery
import jax
import jax.numpy as jnp
import numpy as np

from mpjax.search import base, cmaes

NAME = "cma_1024_runs"
N = 10


def rosenbrock(x: jax.Array) -> jax.Array:
    return jnp.sum(100.0 * (x[1:] - x[:-1] ** 2) ** 2 + (1.0 - x[:-1]) ** 2)


def main(argv: list[str] | None = None) -> dict[str, float]:
    args = _gallery.parse(__doc__, NAME, argv)
    runs, generations = (64, 150) if args.quick else (1024, 600)
    config = cmaes.Config(n=N)
    params = cmaes.default_params(config, sigma0=0.5)
    search = jax.jit(
        jax.vmap(lambda key: base.minimize(key, cmaes.METHOD, rosenbrock, jnp.zeros(N), config, params, generations))
    )
    keys = jax.random.split(jax.random.PRNGKey(0), runs)
    compiled = search.lower(keys).compile()
    start = time.perf_counter()
    result = jax.block_until_ready(compiled(keys))
    seconds = time.perf_counter() - start

    best = np.asarray(result.metrics["best_f"])  # (R, G)
    final = best[:, -1]
    evaluations = np.arange(1, generations + 1) * config.popsize
    fig, axes = _gallery.figure(2, width=5.0)
    q10, q50, q90 = np.quantile(np.maximum(best, 1e-12), [0.1, 0.5, 0.9], axis=0)
    axes[0].fill_between(evaluations, q10, q90, alpha=0.3, label="10–90 % of runs")
    axes[0].semilogy(evaluations, q50, label="median")
    axes[0].set(xlabel="evaluations", ylabel="best cost so far", title=f"CMA-ES on Rosenbrock-{N}, {runs} runs")
    axes[0].legend()
    bins = np.logspace(-12, 2, 40)
    axes[1].hist(np.clip(final, 1e-12, None), bins=bins)
    axes[1].set(xscale="log", xlabel="final best cost (clipped at 1e-12)", ylabel="runs", title="where the runs end")
    _gallery.save(fig, args.out)

    return _gallery.report(
        {
            "runs": float(runs),
            "solved_fraction": float(np.mean(final < 1e-6)),
            "median_final": float(np.median(final)),
            "runs_per_second": runs / seconds,
        },
        args.out,
    )


if __name__ == "__main__":
    main()
    sys.exit(0)
