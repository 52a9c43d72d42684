"""A planning movement primitive learns the via-point task: CMA-ES tunes the cost AICO plans with.

    python examples/pmp_learning.py [--quick] [--out FILE]

What it shows: a PMP (:mod:`mpjax.planning.pmp`, thesis Ch. 8) parametrises not a trajectory
but the *cost* of an optimal-control problem: a via-point g[1] reached at time d[1] with
importance factors r, h, and the known goal. For every sample θ, AICO plans a feedback
controller on the task's model and the rollout engine executes it on the noisy task
(``via-point``: φ̈ = u + ε, ε ~ N(0, 20²); the extrinsic cost rewards passing φ = −0.2 at
t = 0.3 s and stopping at φ = 1 at t = 0.5 s). One CMA-ES generation — λ plans, λ·n noisy
rollouts, the update — is one compiled call (:func:`mpjax.planning.pmp.make_evaluate`).

Panels: the learning curve (the thesis' Fig. 8.4 axis: episodes), the rollouts of the best
PMP with its learned via-point, and its torques. Prints the first and best costs and the learned
via-point (d[1], g[1]) — the thesis reports d[1] ≈ 0.29, g[1] ≈ −0.23 (Table 8.1). A short run
may find another θ of the same behaviour: an attractor g[1] beyond −0.2 with a smaller
precision r[1] pulls the point mass through the task's via-point just as well.
"""

from __future__ import annotations

import sys

import _gallery
import jax
import jax.numpy as jnp
import numpy as np

from mpjax.planning import aico, pmp
from mpjax.search import base, cmaes
from tasks import registry

NAME = "pmp_learning"


def main(argv: list[str] | None = None) -> dict[str, float]:
    args = _gallery.parse(__doc__, NAME, argv)
    generations, n_rollouts = (4, 2) if args.quick else (60, 8)
    task = registry.make("via-point")
    config = pmp.Config(n_state=2, n_control=1, n_steps=task.config.horizon, dt=task.config.dt)
    bounds = pmp.via_point_task_bounds(config)

    def dynamics(x, u):  # the planner's model: the task's own noise-free integrator step
        return task.advance(task.derivative, x, u)

    evaluate_all = pmp.make_evaluate(
        task, config, bounds, aico.Config(), aico.default_params(2), dynamics, n_rollouts, record="full"
    )
    problem = pmp.Problem(x0=jnp.zeros(2), final_state=jnp.array([1.0, 0.0]), limits=None)

    def evaluate(key, z):  # costs (λ,), and the rollouts' positions and actions for the figure
        costs, _, traj = evaluate_all(key, z, problem)
        return costs, (costs, traj.observations[..., 0], traj.actions[..., 0])

    cma = cmaes.Config(n=config.n_search)
    params = cmaes.default_params(cma, sigma0=0.1)  # thesis §8.5: PMP exploration rate 0.1
    box = base.make_bounds(0.0, 1.0, n=config.n_search)

    @jax.jit
    def generation(carry, key):
        return base.generation(key, cmaes.METHOD, evaluate, cma, params, carry, bounds=box, has_aux=True)

    carry = base.start(jax.random.PRNGKey(0), cmaes.METHOD, jnp.full(config.n_search, 0.5), cma, params)
    best, mean, shown = [], [], None
    for key in jax.random.split(jax.random.PRNGKey(1), generations):
        previous = float(carry.best_f)
        carry, metrics, (costs, phi, u) = generation(carry, key)
        best.append(float(metrics["best_f"]))
        mean.append(float(metrics["mean_f"]))
        if float(carry.best_f) < previous:  # this generation holds the best so far: keep its rollouts
            i = int(np.argmin(np.asarray(costs)))
            shown = (np.asarray(phi[i]), np.asarray(u[i]))
    theta = pmp.from_normalized(config, bounds, carry.best_x)
    via_time, via_pos = float(theta.durations[0]), float(theta.via_points[0, 0])

    episodes = np.arange(1, generations + 1) * cma.popsize * n_rollouts
    t = np.arange(task.config.horizon) * task.config.dt
    fig, axes = _gallery.figure(3)
    axes[0].semilogy(episodes, best, label="best so far")
    axes[0].semilogy(episodes, mean, label="population mean")
    axes[0].set(xlabel="episodes", ylabel=f"cost (mean of {n_rollouts} noisy rollouts)", title="PMP-CMA learning")
    axes[0].legend()
    phi, u = shown
    axes[1].plot(t, phi.T, "C0", alpha=0.6)
    axes[1].plot([0.3], [-0.2], "kx", ms=10, mew=2, label="task's via-point")
    axes[1].plot([via_time], [via_pos], "C3o", label=f"learned g[1] = {via_pos:.2f} at d[1] = {via_time:.2f} s")
    axes[1].plot([0.5], [1.0], "k*", ms=10, label="goal")
    axes[1].set(xlabel="time (s)", ylabel="φ", title=f"best PMP, {n_rollouts} noisy rollouts")
    axes[1].legend(fontsize=8)
    axes[2].plot(t, u.T, "C1", alpha=0.6)
    axes[2].set(xlabel="time (s)", ylabel="u", title="its commands (feedback on the noise)")
    _gallery.save(fig, args.out)

    return _gallery.report(
        {"first_cost": best[0], "best_cost": best[-1], "via_time": via_time, "via_position": via_pos},
        args.out,
    )


if __name__ == "__main__":
    main()
    sys.exit(0)
