"""Fixed-step ODE integrators for continuous-time models ẋ = f(x, u).

Notation: x (S,) state, u (A,) control held constant over the step (zero-order hold),
dt the control step, n sub-steps of length h = dt / n.

* ``euler``:               x' = x + h f(x, u)
* ``semi_implicit_euler``: for second-order states x = [q, v] (v = q̇, f = [v, a]):
                           v' = v + h a(q, v, u),  q' = q + h v'   (symplectic Euler, the
                           scheme MuJoCo calls "Euler")
* ``rk4``:                 classical 4th-order Runge-Kutta

All are pure, dtype-preserving, and unrolled over the (static) number of sub-steps so that
a whole control step stays one fused computation.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp

from mpjax._checks import check_choice, check_int, check_positive

Derivative = Callable[[jax.Array, jax.Array], jax.Array]

INTEGRATORS = ("euler", "semi_implicit_euler", "rk4")


def euler_step(f: Derivative, x: jax.Array, u: jax.Array, h: float) -> jax.Array:
    """One explicit Euler step. x: (S,), u: (A,) -> (S,)."""
    return x + h * f(x, u)


def semi_implicit_euler_step(f: Derivative, x: jax.Array, u: jax.Array, h: float) -> jax.Array:
    """One semi-implicit (symplectic) Euler step for x = [q, v] with q̇ = v. x: (2n,)."""
    n = x.shape[-1] // 2
    v_new = x[n:] + h * f(x, u)[n:]
    q_new = x[:n] + h * v_new
    return jnp.concatenate([q_new, v_new])


def rk4_step(f: Derivative, x: jax.Array, u: jax.Array, h: float) -> jax.Array:
    """One classical Runge-Kutta step. x: (S,), u: (A,) -> (S,)."""
    k1 = f(x, u)
    k2 = f(x + 0.5 * h * k1, u)
    k3 = f(x + 0.5 * h * k2, u)
    k4 = f(x + h * k3, u)
    return x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


_STEPS = {
    "euler": euler_step,
    "semi_implicit_euler": semi_implicit_euler_step,
    "rk4": rk4_step,
}


def check_integrator(method: str, substeps: int, dt: float) -> None:
    """Raise ``ValueError`` for an unknown method, substeps < 1 or dt <= 0."""
    check_choice("integrator", method, INTEGRATORS)
    check_int("substeps", substeps, 1)
    check_positive("dt", dt)


def integrate(
    f: Derivative, x: jax.Array, u: jax.Array, dt: float, method: str = "rk4", substeps: int = 1
) -> jax.Array:
    """Advance ``x`` by one control step ``dt`` with ``substeps`` steps of ``method``.

    Args:
      f: the derivative ``f(x, u) -> ẋ``, shapes (S,), (A,) -> (S,).
      x: (S,) state.
      u: (A,) control, held constant over ``dt``.
      dt: control step (static Python float).
      method: one of ``"euler"``, ``"semi_implicit_euler"``, ``"rk4"``.
      substeps: number of equal sub-steps (static).

    Returns:
      (S,) the state after ``dt``.
    """
    check_integrator(method, substeps, dt)
    step = _STEPS[method]
    h = dt / substeps
    for _ in range(substeps):
        x = step(f, x, u, h)
    return x
