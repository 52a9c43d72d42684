"""AICO plans a pendulum swing-up, with and without a torque limit it must respect.

    python examples/aico_torque_limits.py [--quick] [--out FILE]

What it shows: :func:`mpjax.planning.aico.solve` (approximate inference control, thesis Ch. 8)
turns a cost and a differentiable model into a time-varying linear feedback controller. The
pendulum of task ``pendulum-swingup`` (θ = π hanging, 0 upright; 0.5 θ̈ = g sin θ + u) starts
hanging; the cost charges u² and θ² along the way and the upright state at the end. Unlimited,
the plan pushes hard; with |u| ≤ u_max (the switched quadratic penalty of thesis Eq. 8.17,
:func:`mpjax.planning.aico.make_limits`) it swings back and forth to gather energy. Both plans
are one jitted call each (the same compiled program: the limits are an argument).

Prints the largest torque of each plan, the limit, and how far from upright each ends.
"""

from __future__ import annotations

import sys

import _gallery
import jax
import jax.numpy as jnp
import numpy as np

from mpjax.dynamics import pendulum
from mpjax.dynamics.integrators import integrate
from mpjax.planning import aico

NAME = "aico_torque_limits"
DT = 0.02
U_MAX = 3.0


def problem(n_steps: int):
    model = pendulum.default_params(jnp.float64)

    def dynamics(x, u):  # one RK4 step of the thesis' pendulum (zero-order hold)
        return integrate(lambda x, u: pendulum.derivative(model, x, u), x, u, DT, "rk4", 1)

    def cost(x, u, t):
        running = 1e-2 * jnp.sum(u**2) + 1e-2 * x[0] ** 2
        return jnp.where(t == n_steps, 1e3 * x[0] ** 2 + 1e2 * x[1] ** 2, running)

    return dynamics, cost


def main(argv: list[str] | None = None) -> dict[str, float]:
    args = _gallery.parse(__doc__, NAME, argv)
    n_steps, iterations = (100, 40) if args.quick else (200, 250)
    with jax.enable_x64(True):  # the swing-up's information matrices span many decades
        dynamics, cost = problem(n_steps)
        x0 = jnp.asarray([jnp.pi, 0.0])
        xs0, us0 = jnp.tile(x0, (n_steps + 1, 1)), jnp.zeros((n_steps, 1))
        config = aico.Config(max_iterations=iterations, rollout="nonlinear")
        params = aico.default_params(2, damping=0.5, tolerance=1e-7, dtype=jnp.float64)
        solve = jax.jit(lambda limits: aico.solve(config, params, dynamics, cost, x0, xs0, us0, limits))
        free = solve(aico.make_limits(2, 1, u_weight=1e4, dtype=jnp.float64))  # ±inf: no limit
        u_max = U_MAX  # about 60 % of the free plan's peak
        limited = solve(aico.make_limits(2, 1, u_low=-u_max, u_high=u_max, u_weight=1e4, dtype=jnp.float64))
        plans = {"no limit": free, f"|u| ≤ {u_max:.1f}": limited}

        fig, axes = _gallery.figure(3)
        t = np.arange(n_steps + 1) * DT
        for i, (label, plan) in enumerate(plans.items()):
            xs, us = np.asarray(plan.executed_states), np.asarray(plan.executed_controls)
            axes[0].plot(t, xs[:, 0], f"C{i}", label=label)
            axes[1].plot(t[:-1], us[:, 0], f"C{i}", label=label)
            costs = np.asarray(plan.costs)
            axes[2].semilogy(np.flatnonzero(np.isfinite(costs)) + 1, costs[np.isfinite(costs)], f"C{i}", label=label)
        axes[0].axhline(0.0, color="k", lw=0.5)
        axes[0].set(title="angle (0 = upright)", xlabel="time (s)", ylabel="θ (rad)")
        axes[1].axhspan(-u_max, u_max, color="C1", alpha=0.1, label="allowed")
        axes[1].set(title="torque", xlabel="time (s)", ylabel="u")
        axes[2].set(title="AICO iterations", xlabel="iteration", ylabel="intrinsic cost L")
        for ax in axes:
            ax.legend(fontsize=8)
        _gallery.save(fig, args.out)

        result = {
            "u_max": u_max,
            "free_peak_torque": float(np.abs(np.asarray(free.executed_controls)).max()),
            "limited_peak_torque": float(np.abs(np.asarray(limited.executed_controls)).max()),
            "free_final_angle": float(abs(free.executed_states[-1, 0])),
            "limited_final_angle": float(abs(limited.executed_states[-1, 0])),
            "free_iterations": float(free.iterations),
            "limited_iterations": float(limited.iterations),
        }
    return _gallery.report(result, args.out)


if __name__ == "__main__":
    main()
    sys.exit(0)
