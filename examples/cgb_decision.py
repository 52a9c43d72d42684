"""A Continuum Gaussian Bandit decides where to try next: GP posterior, merit, ascents, decision.

    python examples/cgb_decision.py [--quick] [--out FILE]

What it shows: :mod:`mpjax.grasping.cgb` (Kroemer et al. 2010, Algorithm 1) models the reward
of an action x ∈ [0, 1] with a Gaussian process and executes the best local maximum of the
merit M(x) = μ(x) + σ(x), reached by a bounded monotone ascent from every action tried so far
(:func:`mpjax.grasping.cgb.maxima`). One decision (all ascents, the choice) and the rank-one
GP update are one jitted call. The reward here has two peaks (0.8 at x = 0.25, 1.0 at
x = 0.75) and observations carry noise of standard deviation 0.05; the bandit starts from 4
equispaced tries. Panels: the posterior and the merit at an early and at the last decision,
with the ascents' end points and the chosen action; the chosen actions over the trials.

Prints the last decision, its exploitation μ/M, and the mean reward of the last five trials.
"""

from __future__ import annotations

import sys

import _gallery
import jax
import jax.numpy as jnp
import numpy as np

from mpjax.grasping import cgb
from mpjax.regression import gp

NAME = "cgb_decision"
NOISE = 0.05


def reward(x: jax.Array) -> jax.Array:
    """Expected reward (): two Gaussian bumps, the right one higher."""
    return 0.8 * jnp.exp(-0.5 * ((x[0] - 0.25) / 0.06) ** 2) + jnp.exp(-0.5 * ((x[0] - 0.75) / 0.05) ** 2)


def main(argv: list[str] | None = None) -> dict[str, float]:
    args = _gallery.parse(__doc__, NAME, argv)
    trials = 12 if args.quick else 30
    config = cgb.Config(n_dims=1, capacity=4 + trials)
    params = cgb.default_params(config, 0.0, 1.0, lengthscale=0.08, noise_var=NOISE**2)
    x0 = jnp.linspace(0.0, 1.0, 4)[:, None]
    state = cgb.init(config, params, x0, jax.vmap(reward)(x0))

    @jax.jit
    def trial(state, key):
        action, info = cgb.ask(key, config, params, state)
        observed = reward(action) + NOISE * jax.random.normal(key)
        found = cgb.maxima(config, params, state)  # the ascents' end points behind the decision (for the figure)
        return cgb.tell(config, params, state, action, observed), action, info, found

    grid = jnp.linspace(0.0, 1.0, 200)[:, None]
    snapshots, actions, exploitation, rewards = {}, [], [], []
    early = 2
    for i, key in enumerate(jax.random.split(jax.random.PRNGKey(0), trials)):
        new, action, info, found = trial(state, key)
        if i in (early, trials - 1):
            mean, var = gp.predict(state.gp, grid)
            snapshots[i] = (state, np.asarray(mean), np.sqrt(np.maximum(np.asarray(var), 0.0)), found, float(action[0]))
        actions.append(float(action[0]))
        exploitation.append(float(info["exploitation"]))
        rewards.append(float(reward(action)))
        state = new

    g = np.asarray(grid[:, 0])
    fig, axes = _gallery.figure(3)
    for ax, (i, (s, mean, std, found, chosen)) in zip(axes[:2], snapshots.items(), strict=True):
        n = int(s.gp.count)
        ax.plot(g, np.asarray(jax.vmap(reward)(grid)), "k--", lw=1, label="true expected reward")
        ax.fill_between(g, mean - std, mean + std, alpha=0.25, label="GP μ ± σ")
        ax.plot(g, mean + std, "C1", label="merit M = μ + σ")
        ax.plot(np.asarray(s.gp.x[:n, 0]), np.asarray(s.gp.y[:n]), "ko", ms=4, label="tried actions")
        valid = np.asarray(found.valid)
        ax.plot(np.asarray(found.x[valid, 0]), np.asarray(found.merit[valid]), "C2^", ms=7, label="ascent ends")
        ax.axvline(chosen, color="C3", label=f"decision x* = {chosen:.3f}")
        ax.set(xlabel="action x", title=f"decision {i + 1} (after {n} tries)", ylim=(-0.75, 1.3))
        ax.legend(fontsize=6.5, loc="lower center", ncol=3)
    axes[2].plot(np.arange(1, trials + 1), actions, "o-", label="chosen x*")
    axes[2].plot(np.arange(1, trials + 1), exploitation, "s-", label="exploitation μ/M")
    axes[2].axhline(0.75, color="k", lw=0.5)
    axes[2].set(xlabel="decision", title="decisions over the trials", ylim=(0, 1.1))
    axes[2].legend(fontsize=8)
    _gallery.save(fig, args.out)

    return _gallery.report(
        {
            "last_action": actions[-1],
            "last_exploitation": exploitation[-1],
            "mean_reward_last5": float(np.mean(rewards[-5:])),
        },
        args.out,
    )


if __name__ == "__main__":
    main()
    sys.exit(0)
