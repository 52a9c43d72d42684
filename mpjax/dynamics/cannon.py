"""Cannon ball with a horizontal wind force (thesis Ch. 10, the VIP toy task).

Notation: α launch angle, v launch speed, f horizontal wind force (N, +x = towards the
target), m ball mass (1 kg), g gravity. State x = [p_x, p_y, v_x, v_y]; launch from the
origin.

    ẍ = f / m,   ÿ = −g

The thesis gives neither g, launch height, wind direction nor drag (spec part 4 §3.2).
**Chosen:** g = 9.81, launch and impact at height 0, a tail wind (f ≥ 0 pushes the ball
towards the target, so targets up to 10 m stay reachable with v ≤ 10 m/s), no drag. With
t* = 2 v sin α / g the impact point is

    x_impact = v cos α · t* + ½ (f/m) t*²
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def derivative(mass: jax.Array | float, gravity: jax.Array | float, wind: jax.Array | float, x: jax.Array) -> jax.Array:
    """ẋ for x = [p_x, p_y, v_x, v_y] (4,) -> (4,)."""
    return jnp.stack([x[2], x[3], wind / mass, -gravity * jnp.ones_like(x[3])])


def flight_time(alpha: jax.Array | float, speed: jax.Array | float, gravity: jax.Array | float) -> jax.Array:
    """Time until the ball returns to height 0 ()."""
    return 2.0 * speed * jnp.sin(alpha) / gravity


def impact_distance(
    alpha: jax.Array | float,
    speed: jax.Array | float,
    wind: jax.Array | float,
    mass: jax.Array | float,
    gravity: jax.Array | float,
) -> jax.Array:
    """Closed-form x_impact () for launch angle α and speed v."""
    t = flight_time(alpha, speed, gravity)
    return speed * jnp.cos(alpha) * t + 0.5 * (wind / mass) * t**2


def time_to_ground(y: jax.Array | float, vy: jax.Array | float, gravity: jax.Array | float) -> jax.Array:
    """Smallest τ >= 0 with y + vy τ − ½ g τ² = 0, for y >= 0 ()."""
    return (vy + jnp.sqrt(jnp.maximum(vy**2 + 2.0 * gravity * y, 0.0))) / gravity
