"""Pendulum of the swing-up task, thesis Ch. 4 (after Riedmiller 2005) and Ch. 7.

Notation: θ angle from the **upright** position (θ = π hangs down), θ̇ its rate, u the
torque (N·m), m mass, l length, g gravity. State x = [θ, θ̇].

Equation of motion exactly as printed in the thesis (Ch. 4, spec part 1 §3.10):

    0.5 · m · l² · θ̈ = m · g · sin θ + u                                   (thesis Ch. 4)

(the gravity term carries no l; with m = l = 1 this is θ̈ = 2 (g sin θ + u)). No friction.

Energy, conserved for u = 0: E = 0.25 · m · l² · θ̇² + m · g · cos θ
(d/dt of it is θ̇ (0.5 m l² θ̈ − m g sin θ) = θ̇ u).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax.typing import DTypeLike

from mpjax._struct import pytree_dataclass


@pytree_dataclass
class PendulumParams:
    """Physical constants (scalars, any float dtype). Defaults are the thesis' m = l = 1."""

    mass: jax.Array
    length: jax.Array
    gravity: jax.Array


def default_params(dtype: DTypeLike = jnp.float32) -> PendulumParams:
    """m = 1 kg, l = 1 m (thesis Ch. 4), g = 9.81 m/s² (not given in the thesis)."""
    return PendulumParams(
        mass=jnp.asarray(1.0, dtype), length=jnp.asarray(1.0, dtype), gravity=jnp.asarray(9.81, dtype)
    )


def derivative(params: PendulumParams, x: jax.Array, u: jax.Array) -> jax.Array:
    """ẋ for x = [θ, θ̇] (2,), u (1,) -> (2,)."""
    theta, theta_dot = x[0], x[1]
    inertia = 0.5 * params.mass * params.length**2
    theta_ddot = (params.mass * params.gravity * jnp.sin(theta) + u[0]) / inertia  # thesis Ch. 4
    return jnp.stack([theta_dot, theta_ddot])


def energy(params: PendulumParams, x: jax.Array) -> jax.Array:
    """Mechanical energy E(x) (), conserved when u = 0."""
    return 0.25 * params.mass * params.length**2 * x[1] ** 2 + params.mass * params.gravity * jnp.cos(x[0])
