"""A DMP imitates a demonstration, then generalises it to new goals and a new duration.

    python examples/dmp_imitation.py [--quick] [--out FILE]

What it shows: :func:`mpjax.primitives.dmp.imitate` fits a 2-D DMP (Schaal form, K basis
functions per dimension) to one demonstrated planar reach (a minimum-jerk path with a bump);
the fitted weights then replay the demo, reach other goals (the same forcing term, a new point
attractor g), and run slower (τ scaled by 1.5: the same path, stretched in time). A batch of
goals is one call of :func:`mpjax.primitives.dmp.rollout_batch`.

Prints the imitation's relative error and the goal errors of the generalised movements.
"""

from __future__ import annotations

import dataclasses
import sys

import _gallery
import jax
import jax.numpy as jnp
import numpy as np

from mpjax.primitives import dmp

NAME = "dmp_imitation"


def demonstration(n_steps: int, dt: float) -> np.ndarray:
    """(N+1, 2) a planar reach from (0, 0) to (1, 0.5): minimum jerk plus a sideways bump."""
    s = np.linspace(0.0, 1.0, n_steps + 1)
    jerk = 10 * s**3 - 15 * s**4 + 6 * s**5
    bump = 0.35 * np.sin(np.pi * s) ** 2
    return np.stack([jerk, 0.5 * jerk + bump], axis=1).astype(np.float32)


def main(argv: list[str] | None = None) -> dict[str, float]:
    args = _gallery.parse(__doc__, NAME, argv)
    n_basis, n_steps = (10, 50) if args.quick else (20, 200)
    dt = 1.0 / n_steps
    config = dmp.SCHAAL.config(2, n_basis=n_basis, dt=dt, n_steps=n_steps)
    demo = demonstration(n_steps, dt)
    # jitted (config static): one compiled program each instead of many small op-by-op dispatches
    params = jax.jit(dmp.imitate, static_argnums=0)(config, jnp.asarray(demo))
    rollout = jax.jit(dmp.rollout, static_argnums=0)
    replay = rollout(config, params)

    # new goals: the same weights, a batch of point attractors in one call
    goals = jnp.asarray([[1.0, 0.5], [0.8, 1.0], [1.2, 0.0], [0.5, 0.8]], jnp.float32)
    batch = jax.tree.map(lambda v: jnp.broadcast_to(v, (goals.shape[0], *jnp.shape(v))), params)
    batch = dataclasses.replace(batch, goal=goals)
    moved = jax.jit(dmp.rollout_batch, static_argnums=0)(config, batch)

    # slower: τ × 1.5 on a grid long enough for it
    slow_config = dataclasses.replace(config, n_steps=int(1.5 * n_steps))
    slow = rollout(slow_config, dataclasses.replace(params, tau=params.tau * 1.5))

    y, ym, ys = np.asarray(replay.y), np.asarray(moved.y), np.asarray(slow.y)
    fig, axes = _gallery.figure(3)
    axes[0].plot(demo[:, 0], demo[:, 1], "k", lw=4, alpha=0.3, label="demonstration")
    axes[0].plot(y[:, 0], y[:, 1], "C0", label=f"DMP replay (K = {n_basis})")
    axes[0].set(title="imitation", xlabel="y₁", ylabel="y₂", aspect="equal")
    axes[0].legend(fontsize=8)
    for i, g in enumerate(np.asarray(goals)):
        axes[1].plot(ym[i, :, 0], ym[i, :, 1], f"C{i}")
        axes[1].plot(*g, "o", color=f"C{i}")
    axes[1].plot(demo[:, 0], demo[:, 1], "k", lw=4, alpha=0.2)
    axes[1].set(title="new goals g (dots), same weights", xlabel="y₁", ylabel="y₂", aspect="equal")
    t, ts = np.arange(len(y)) * dt, np.arange(len(ys)) * dt
    for d, label in ((0, "y₁"), (1, "y₂")):
        axes[2].plot(t, y[:, d], f"C{d}", label=f"{label}, τ = {float(params.tau):.2f} s")
        axes[2].plot(ts, ys[:, d], f"C{d}--", label=f"{label}, τ × 1.5")
    axes[2].set(title="temporal scaling", xlabel="time (s)")
    axes[2].legend(fontsize=8)
    _gallery.save(fig, args.out)

    result = {
        "imitation_rel_error": float(np.linalg.norm(y - demo) / np.linalg.norm(demo - demo[0])),
        "goal_error_max": float(np.max(np.linalg.norm(ym[:, -1] - np.asarray(goals), axis=1))),
        "slow_end_error": float(np.linalg.norm(ys[-1] - demo[-1])),
    }
    return _gallery.report(result, args.out)


if __name__ == "__main__":
    main()
    sys.exit(0)
