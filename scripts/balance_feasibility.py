"""Which pushes can the ``balance-2link`` model balance at all? (calibration of the push point)

The thesis gives no push point for the 2-link balancer (Ch. 7/10; spec part 4 §3.3). Atkeson &
Stephens (2007), whose model it follows, report that the ankle strategy suffices up to a
push of about 17.5 N·s and the ankle-hip strategy is needed above (Ch. 7 reproduces it:
ankle for F = 10, 15; ankle-hip for F = 20, 25). This script measures, for a push at a given
height of the upper link, the largest push F that two reference controllers balance for 5 s:

* **ankle only**: the hip held stiff (PD, K_P = 2000, K_D = 200), the best ankle PD gain pair of
  a grid (K_P ∈ [100, 3000], K_D ∈ [10, 600]); the hip never bends, i.e. the ankle strategy;
* **LQR**: the saturated infinite-horizon LQR of the upright linearisation, Q = diag(100, 100, 1,
  1), R = diag(10⁻², 10⁻⁵) (uses the hip freely, i.e. an ankle-hip strategy).

Usage: ``python scripts/balance_feasibility.py [--distances 1.0 0.5 0.0] [--forces 0:30:0.5]``
(a few seconds on a CPU). The result decides ``tasks.balance``'s push point (its docstring).
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp
import numpy as np

from tasks import base, registry


def simulate(task, forces, gain_fn):
    """Fall flags (F,) of the 5-s episodes of pushes ``forces`` under u = gain_fn(x)."""
    cfg = task.config

    def episode(force):
        q = jnp.zeros((2,))
        x0 = jnp.concatenate([q, task.push_velocity(q, force[None])])

        def body(carry, _):
            x, fallen = carry
            u = task.applied_control(jax.random.PRNGKey(0), gain_fn(x))
            x = task.advance(task.derivative, x, u)
            fallen = fallen | ~jnp.all((x[:2] >= task.params.chain.joint_low) & (x[:2] <= task.params.chain.joint_high))
            return (x, fallen), None

        (_, fallen), _ = jax.lax.scan(body, (x0, jnp.zeros((), bool)), None, cfg.horizon)
        return fallen

    return jax.jit(jax.vmap(episode))(forces)


def lqr_gain(task) -> np.ndarray:
    return base.lqr_gain(task, (100.0, 100.0, 1.0, 1.0), (1e-2, 1e-5))


def largest_balanced(forces: np.ndarray, fallen: np.ndarray) -> float:
    """The largest F such that every push up to F is balanced (0 if the smallest falls)."""
    first_fall = np.argmax(fallen) if fallen.any() else len(forces)
    return float(forces[first_fall - 1]) if first_fall > 0 else 0.0


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument(
        "--distances",
        type=float,
        nargs="+",
        default=[1.0, 0.5, 0.0],
        help="push heights along the upper link (m from the hip; 1.0 = its top)",
    )
    parser.add_argument("--forces", default="0:30:0.5", help="start:stop:step of the pushes (N·s)")
    args = parser.parse_args(argv)
    lo, hi, step = (float(v) for v in args.forces.split(":"))
    forces = np.arange(lo, hi + 1e-9, step)
    kp, kd = np.meshgrid(np.linspace(100, 3000, 30), np.linspace(10, 600, 30))
    print(f"{'push height (m)':>16} {'ankle only (N·s)':>17} {'LQR (N·s)':>10}  Δq̇ at F = 25 (rad/s)")
    for distance in args.distances:
        task = registry.make("balance-2link")
        task = task.replace(params=task.params.replace(push_distance=jnp.full((1,), distance, jnp.float32)))
        k = jnp.asarray(lqr_gain(task), jnp.float32)
        lqr = largest_balanced(forces, np.asarray(simulate(task, jnp.asarray(forces), lambda x: -k @ x)))

        def ankle_fallen(kp_a, kd_a):
            gain = lambda x: -jnp.stack([kp_a * x[0] + kd_a * x[2], 2000.0 * x[1] + 200.0 * x[3]])  # noqa: E731
            return simulate(task, jnp.asarray(forces), gain)

        fallen = np.asarray(jax.vmap(ankle_fallen)(jnp.asarray(kp.ravel()), jnp.asarray(kd.ravel())))
        ankle = max(largest_balanced(forces, f) for f in fallen)
        jump = np.asarray(task.push_velocity(jnp.zeros(2), jnp.asarray([25.0])))
        print(f"{distance:16.2f} {ankle:17.1f} {lqr:10.1f}  ({jump[0]:+.2f}, {jump[1]:+.2f})")


if __name__ == "__main__":
    main()
