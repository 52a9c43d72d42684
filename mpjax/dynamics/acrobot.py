"""Acrobot (Sutton & Barto 1998, "book" dynamics) with the thesis' constants (Ch. 4).

Notation: θ₁ angle of link 1 from hanging straight **down**, θ₂ angle of link 2 relative to
link 1, τ torque at the elbow (joint 2 only: underactuated). State x = [θ₁, θ₂, θ̇₁, θ̇₂].
m masses, l lengths, l_c distances joint → centre of mass, I moments of inertia about the
centre of mass, g gravity.

    d₁ = m₁l_c1² + m₂(l₁² + l_c2² + 2 l₁ l_c2 cos θ₂) + I₁ + I₂
    d₂ = m₂(l_c2² + l₁ l_c2 cos θ₂) + I₂
    φ₂ = m₂ l_c2 g cos(θ₁ + θ₂ − π/2)
    φ₁ = −m₂l₁l_c2 θ̇₂² sin θ₂ − 2 m₂l₁l_c2 θ̇₂θ̇₁ sin θ₂ + (m₁l_c1 + m₂l₁) g cos(θ₁ − π/2) + φ₂
    θ̈₂ = (τ + d₂/d₁ φ₁ − m₂l₁l_c2 θ̇₁² sin θ₂ − φ₂) / (m₂l_c2² + I₂ − d₂²/d₁)
    θ̈₁ = −(d₂θ̈₂ + φ₁) / d₁

Constants: the thesis gives m₁ = m₂ = 1 kg, l₁ = l₂ = 0.5 m, |τ| ≤ 5 (spec part 1 §3.10).
It does not give l_c, I or g. **Chosen:** uniform rods, so l_c = l/2 = 0.25 m and
I = m l²/12 = 1/48 kg·m² about the centre of mass; g = 9.8 m/s² as in Sutton & Barto.
(Sutton & Barto's own l = 1, l_c = 0.5, I = 1 are a unit-rod convention that does not
scale to l = 0.5.) Velocity limits |θ̇₁| ≤ 4π, |θ̇₂| ≤ 9π (Sutton & Barto) are applied by
the task after each step, as gymnasium does.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax.typing import DTypeLike

from mpjax._struct import pytree_dataclass

MAX_VEL_1 = 4 * jnp.pi
MAX_VEL_2 = 9 * jnp.pi


@pytree_dataclass
class AcrobotParams:
    """Physical constants (scalars)."""

    m1: jax.Array
    m2: jax.Array
    l1: jax.Array
    l2: jax.Array
    lc1: jax.Array
    lc2: jax.Array
    i1: jax.Array
    i2: jax.Array
    gravity: jax.Array


def default_params(dtype: DTypeLike = jnp.float32) -> AcrobotParams:
    """Thesis constants (m = 1, l = 0.5) with uniform-rod l_c and I; g = 9.8."""
    m, l = 1.0, 0.5
    c = lambda v: jnp.asarray(v, dtype)  # noqa: E731
    return AcrobotParams(
        m1=c(m),
        m2=c(m),
        l1=c(l),
        l2=c(l),
        lc1=c(l / 2),
        lc2=c(l / 2),
        i1=c(m * l**2 / 12),
        i2=c(m * l**2 / 12),
        gravity=c(9.8),
    )


def derivative(p: AcrobotParams, x: jax.Array, u: jax.Array) -> jax.Array:
    """ẋ for x = [θ₁, θ₂, θ̇₁, θ̇₂] (4,), u = [τ] (1,) -> (4,). Sutton & Barto (1998)."""
    th1, th2, dth1, dth2 = x[0], x[1], x[2], x[3]
    tau = u[0]
    d1 = p.m1 * p.lc1**2 + p.m2 * (p.l1**2 + p.lc2**2 + 2 * p.l1 * p.lc2 * jnp.cos(th2)) + p.i1 + p.i2
    d2 = p.m2 * (p.lc2**2 + p.l1 * p.lc2 * jnp.cos(th2)) + p.i2
    phi2 = p.m2 * p.lc2 * p.gravity * jnp.cos(th1 + th2 - jnp.pi / 2)
    phi1 = (
        -p.m2 * p.l1 * p.lc2 * dth2**2 * jnp.sin(th2)
        - 2 * p.m2 * p.l1 * p.lc2 * dth2 * dth1 * jnp.sin(th2)
        + (p.m1 * p.lc1 + p.m2 * p.l1) * p.gravity * jnp.cos(th1 - jnp.pi / 2)
        + phi2
    )
    ddth2 = (tau + d2 / d1 * phi1 - p.m2 * p.l1 * p.lc2 * dth1**2 * jnp.sin(th2) - phi2) / (
        p.m2 * p.lc2**2 + p.i2 - d2**2 / d1
    )
    ddth1 = -(d2 * ddth2 + phi1) / d1
    return jnp.stack([dth1, dth2, ddth1, ddth2])


def tip_height(p: AcrobotParams, x: jax.Array) -> jax.Array:
    """Height of the tip of link 2 above the pivot () (−l₁−l₂ hanging, +l₁+l₂ upright)."""
    return -p.l1 * jnp.cos(x[0]) - p.l2 * jnp.cos(x[0] + x[1])
