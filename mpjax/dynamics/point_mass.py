"""k-dimensional point mass (double integrator) with box limits.

Notation: p (k,) position, v (k,) velocity, a (k,) applied force, m mass.
State x = [p, v] (2k,).

    ṗ = v,   v̇ = a / m

Used by the dynamic puddle worlds of thesis Ch. 4 (m = 1 kg, |a_d| ≤ 2 N, positions in
[0, 1], velocities in [−1, 1], dt = 0.1 s) and by the 1-D via-point system φ̈ = u of Ch. 8
(where u is the acceleration, i.e. m = 1).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def derivative(mass: jax.Array, x: jax.Array, u: jax.Array) -> jax.Array:
    """ẋ for x = [p, v] (2k,), force u (k,) -> (2k,)."""
    k = x.shape[-1] // 2
    return jnp.concatenate([x[k:], u / mass])


def box_step(
    x: jax.Array,
    u: jax.Array,
    dt: float,
    mass: jax.Array,
    pos_low: jax.Array | float,
    pos_high: jax.Array | float,
    vel_limit: jax.Array | float,
) -> tuple[jax.Array, jax.Array]:
    """Semi-implicit Euler step with velocity clipping and a stopping boundary.

    v' = clip(v + dt·u/m, −v_max, v_max),  p' = p + dt·v'. If p' would leave the box, p' is
    clipped into it and **all** velocities are set to zero (thesis Ch. 4: "whenever the
    agent was about to leave the predefined area, the velocities were set to zero").

    Args:
      x: (2k,) state; u: (k,) force; dt: step; mass: (); pos_low/pos_high: (k,) or ();
      vel_limit: () or (k,).

    Returns:
      ``(x_next (2k,), left_area () bool)``.
    """
    k = x.shape[-1] // 2
    v = jnp.clip(x[k:] + dt * u / mass, -vel_limit, vel_limit)
    p = x[:k] + dt * v
    outside = jnp.any((p < pos_low) | (p > pos_high))
    p = jnp.clip(p, pos_low, pos_high)
    v = jnp.where(outside, jnp.zeros_like(v), v)
    return jnp.concatenate([p, v]), outside
