"""Planar serial n-link chain on a fixed pivot: rigid-body dynamics, limits and pushes.

Notation (all per link i = 0 … n−1, counted from the ground pivot):
  q_i        joint angle of link i relative to link i−1 (link 0: relative to vertical)
  o_i        constant joint offset (e.g. π for an arm that hangs down when q = 0)
  φ_i        absolute link angle, φ = S (q + o), S lower-triangular ones (φ_i = Σ_{j≤i})
  u(φ)       link direction (−sin φ, cos φ): φ = 0 points up, φ > 0 is counter-clockwise
             (x to the right, y up)
  l_i        joint-to-joint length (where link i+1 attaches)
  c_i        distance from joint i to the centre of mass of link i, along u(φ_i)
  m_i, I_i   mass and moment of inertia about the centre of mass
  M_{>i}     Σ_{k>i} m_k, the mass carried beyond link i
  b_i        viscous joint friction, τ_f = −b ⊙ q̇

Lagrangian derivation in absolute angles (the chain's kinetic energy only couples
absolute angles through cos(φ_a − φ_b)):

  T = ½ Σ_{a,b} μ_ab cos(φ_a − φ_b) φ̇_a φ̇_b,      V = g Σ_a κ_a cos φ_a
  κ_a  = m_a c_a + l_a M_{>a}
  μ_aa = I_a + m_a c_a² + l_a² M_{>a},   μ_ab = l_a κ_b (a < b),   μ_ba = μ_ab

Euler–Lagrange equations give, with Q_φ = S⁻ᵀ Q_q the generalised forces in absolute
coordinates (Q_φ,a = Q_q,a − Q_q,a+1) and Q_q = τ − b ⊙ q̇,

  Σ_b μ_ab cos(φ_a − φ_b) φ̈_b = Q_φ,a − Σ_b μ_ab sin(φ_a − φ_b) φ̇_b² + g κ_a sin φ_a

and q̈ = S⁻¹ φ̈ (first differences). The joint-space mass matrix is M(q) = Sᵀ M_φ S. The
tests check these closed forms against automatic differentiation of T and V.

Impulse push: an impulse F (N·s, (2,)) at a point p on link k changes the velocities
instantaneously by Δq̇ = M(q)⁻¹ J_p(q)ᵀ F, i.e. the generalised momentum by J_pᵀ F.

Presets (:func:`two_link_balancer`, :func:`four_link_balancer`) carry the thesis' balancing
models; their docstrings document the constants the texts leave open.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import numpy.typing as npt
from jax.typing import DTypeLike

from mpjax._linalg import spd_solve
from mpjax._struct import pytree_dataclass


@pytree_dataclass
class ChainParams:
    """Constants of an n-link chain. Every field is (n,) except ``gravity`` ()."""

    length: jax.Array
    com: jax.Array
    mass: jax.Array
    inertia: jax.Array
    offset: jax.Array
    friction: jax.Array
    torque_limit: jax.Array
    joint_low: jax.Array
    joint_high: jax.Array
    gravity: jax.Array

    @property
    def n_links(self) -> int:
        return self.mass.shape[-1]


def make_chain(
    length: npt.ArrayLike,
    mass: npt.ArrayLike,
    com: npt.ArrayLike | None = None,
    inertia: npt.ArrayLike | None = None,
    offset: npt.ArrayLike | None = None,
    friction: npt.ArrayLike | None = None,
    torque_limit: npt.ArrayLike | None = None,
    joint_low: npt.ArrayLike | None = None,
    joint_high: npt.ArrayLike | None = None,
    gravity: float = 9.81,
    dtype: DTypeLike | None = None,
) -> ChainParams:
    """Build and validate :class:`ChainParams` from per-link sequences.

    Defaults: centre of mass mid-link, uniform-rod inertia m l²/12, no offset, no friction,
    unlimited torques and joints.

    Args:
      dtype: float dtype of every field; default: JAX's default float, float64 under
        ``jax_enable_x64`` (resolved at call time). The chain's functions require states of
        this dtype (see :func:`check_state_dtype`).

    Raises:
      ValueError: on mismatched lengths, non-positive masses/lengths, negative inertia or
        friction, non-positive torque limits, or joint_low >= joint_high.
    """
    length = np.asarray(length, np.float64)
    mass = np.asarray(mass, np.float64)
    n = length.shape[0]
    if length.ndim != 1 or n < 1:
        raise ValueError(f"length={length.tolist()} must be a non-empty 1-D sequence")

    def per_link(name: str, value: npt.ArrayLike | None, default: npt.ArrayLike) -> np.ndarray:
        arr = np.asarray(default if value is None else value, np.float64)
        if arr.ndim > 1 or (arr.ndim == 1 and arr.shape[0] != n):
            raise ValueError(f"{name}={arr.tolist()} must have {n} entries (one per link) or be a scalar")
        return np.broadcast_to(arr, (n,))

    if mass.shape != (n,):
        raise ValueError(f"mass={mass.tolist()} must have {n} entries (one per link)")
    com = per_link("com", com, length / 2)
    inertia = per_link("inertia", inertia, mass * length**2 / 12)
    offset = per_link("offset", offset, 0.0)
    friction = per_link("friction", friction, 0.0)
    torque_limit = per_link("torque_limit", torque_limit, np.inf)
    joint_low = per_link("joint_low", joint_low, -np.inf)
    joint_high = per_link("joint_high", joint_high, np.inf)
    if np.any(length <= 0):
        raise ValueError(f"length={length.tolist()} must be > 0")
    if np.any(mass <= 0):
        raise ValueError(f"mass={mass.tolist()} must be > 0")
    if np.any(inertia < 0):
        raise ValueError(f"inertia={inertia.tolist()} must be >= 0")
    if np.any(friction < 0):
        raise ValueError(f"friction={friction.tolist()} must be >= 0")
    if np.any(torque_limit <= 0):
        raise ValueError(f"torque_limit={torque_limit.tolist()} must be > 0")
    if np.any(joint_low >= joint_high):
        raise ValueError(f"joint_low={joint_low.tolist()} must be < joint_high={joint_high.tolist()} per joint")
    dtype = jnp.result_type(float) if dtype is None else dtype
    c = lambda v: jnp.asarray(v, dtype)  # noqa: E731
    return ChainParams(
        length=c(length),
        com=c(com),
        mass=c(mass),
        inertia=c(inertia),
        offset=c(offset),
        friction=c(friction),
        torque_limit=c(torque_limit),
        joint_low=c(joint_low),
        joint_high=c(joint_high),
        gravity=c(gravity),
    )


def _float_dtype(value: object) -> np.dtype | None:
    """The canonical float dtype of an array (None for Python scalars, weak types, ints)."""
    dtype = getattr(value, "dtype", None)
    if dtype is None or getattr(value, "weak_type", False):
        return None
    dtype = jax.dtypes.canonicalize_dtype(dtype)
    return dtype if jnp.issubdtype(dtype, jnp.floating) else None


def check_state_dtype(p: ChainParams, *states: object) -> None:
    """Raise ``ValueError`` when a state array's float dtype differs from the chain's.

    A Python-level (trace-time) comparison with no runtime cost. Mixing would silently
    promote: a float32 chain with a float64 state computes in float32 precision but returns
    float64 (errors ~1e-5 relative instead of ~1e-16). Python scalars, weakly typed and
    integer arrays are accepted (they take the chain's dtype).
    """
    chain = _float_dtype(p.mass)
    if chain is None:
        return
    for state in states:
        got = _float_dtype(state)
        if got is not None and got != chain:
            raise ValueError(
                f"chain dtype {chain.name} != state dtype {got.name}; build the chain with "
                f"make_chain(..., dtype=jnp.{got.name}) (or a preset's dtype=) or cast the state"
            )


# ---------------------------------------------------------------------------------------
# Kinematics


def absolute_angles(p: ChainParams, q: jax.Array) -> jax.Array:
    """φ = S (q + o). q: (n,) -> (n,)."""
    check_state_dtype(p, q)
    return jnp.cumsum(q + p.offset)


def _direction(phi: jax.Array) -> jax.Array:
    """u(φ) = (−sin φ, cos φ) for (n,) angles -> (n, 2)."""
    return jnp.stack([-jnp.sin(phi), jnp.cos(phi)], axis=-1)


def joint_positions(p: ChainParams, q: jax.Array) -> jax.Array:
    """Positions of the pivot, every joint and the chain's end. q: (n,) -> (n+1, 2)."""
    check_state_dtype(p, q)
    segments = p.length[:, None] * _direction(absolute_angles(p, q))
    return jnp.concatenate([jnp.zeros((1, 2), q.dtype), jnp.cumsum(segments, axis=0)], axis=0)


def com_positions(p: ChainParams, q: jax.Array) -> jax.Array:
    """Centre of mass of every link. q: (n,) -> (n, 2)."""
    check_state_dtype(p, q)
    joints = joint_positions(p, q)[:-1]
    return joints + p.com[:, None] * _direction(absolute_angles(p, q))


def center_of_mass(p: ChainParams, q: jax.Array) -> jax.Array:
    """Whole-body centre of mass. q: (n,) -> (2,)."""
    check_state_dtype(p, q)
    return (p.mass[:, None] * com_positions(p, q)).sum(0) / p.mass.sum()


def point_position(p: ChainParams, q: jax.Array, link: int, distance: jax.Array | float) -> jax.Array:
    """Point on ``link`` at ``distance`` from its joint along the link. -> (2,)."""
    check_state_dtype(p, q)
    joints = joint_positions(p, q)
    return joints[link] + distance * _direction(absolute_angles(p, q))[link]


def point_jacobian(p: ChainParams, q: jax.Array, link: int, distance: jax.Array | float) -> jax.Array:
    """∂p/∂q of the point of :func:`point_position`. -> (2, n).

    In absolute angles column a is l_a u'(φ_a) for a < link, distance·u'(φ_link) for
    a = link and 0 beyond, with u'(φ) = (−cos φ, −sin φ); ∂φ/∂q = S.
    """
    check_state_dtype(p, q)
    n = p.n_links
    phi = absolute_angles(p, q)
    du = jnp.stack([-jnp.cos(phi), -jnp.sin(phi)], axis=0)  # (2, n)
    idx = jnp.arange(n)
    arm = jnp.where(idx < link, p.length, jnp.where(idx == link, distance, 0.0))
    jac_abs = du * arm[None, :]
    return jac_abs @ jnp.tril(jnp.ones((n, n), q.dtype))


# ---------------------------------------------------------------------------------------
# Dynamics


def _inertia_coefficients(p: ChainParams) -> tuple[jax.Array, jax.Array]:
    """κ (n,) and μ (n, n) of the module docstring."""
    beyond = jnp.cumsum(p.mass[::-1])[::-1] - p.mass  # M_{>a}
    kappa = p.mass * p.com + p.length * beyond
    diag = p.inertia + p.mass * p.com**2 + p.length**2 * beyond
    n = p.n_links
    a = jnp.arange(n)
    upper = p.length[:, None] * kappa[None, :]  # μ_ab = l_a κ_b for a < b
    mu = jnp.where(a[:, None] < a[None, :], upper, upper.T)
    mu = jnp.where(a[:, None] == a[None, :], diag[:, None] * jnp.ones((1, n), diag.dtype), mu)
    return kappa, mu


def mass_matrix_absolute(p: ChainParams, phi: jax.Array) -> jax.Array:
    """M_φ(φ)_ab = μ_ab cos(φ_a − φ_b). phi: (n,) -> (n, n)."""
    check_state_dtype(p, phi)
    _, mu = _inertia_coefficients(p)
    return mu * jnp.cos(phi[:, None] - phi[None, :])


def mass_matrix(p: ChainParams, q: jax.Array) -> jax.Array:
    """Joint-space mass matrix M(q) = Sᵀ M_φ S. q: (n,) -> (n, n)."""
    check_state_dtype(p, q)
    s = jnp.tril(jnp.ones((p.n_links, p.n_links), q.dtype))
    return s.T @ mass_matrix_absolute(p, absolute_angles(p, q)) @ s


def _to_absolute_forces(tau: jax.Array) -> jax.Array:
    """Q_φ = S⁻ᵀ Q_q: Q_φ,a = Q_q,a − Q_q,a+1. (n,) -> (n,)."""
    return tau - jnp.concatenate([tau[1:], jnp.zeros((1,), tau.dtype)])


def _to_joint_rates(phi_rates: jax.Array) -> jax.Array:
    """q̇ = S⁻¹ φ̇: first differences. (n,) -> (n,)."""
    return phi_rates - jnp.concatenate([jnp.zeros((1,), phi_rates.dtype), phi_rates[:-1]])


def forward_dynamics(p: ChainParams, q: jax.Array, qd: jax.Array, tau: jax.Array) -> jax.Array:
    """Joint accelerations q̈ for torques τ. q, qd, tau: (n,) -> (n,).

    Torques are used as given; clipping to ``torque_limit`` is the caller's choice
    (see :func:`clip_torque`).
    """
    check_state_dtype(p, q, qd)
    kappa, mu = _inertia_coefficients(p)
    phi = absolute_angles(p, q)
    phid = jnp.cumsum(qd)
    diff = phi[:, None] - phi[None, :]
    m_abs = mu * jnp.cos(diff)
    coriolis = (mu * jnp.sin(diff)) @ (phid**2)
    gravity = p.gravity * kappa * jnp.sin(phi)
    rhs = _to_absolute_forces(tau - p.friction * qd) - coriolis + gravity
    return _to_joint_rates(spd_solve(m_abs, rhs))


def derivative(p: ChainParams, x: jax.Array, tau: jax.Array) -> jax.Array:
    """ẋ for x = [q, q̇] (2n,), τ (n,) -> (2n,)."""
    check_state_dtype(p, x)
    n = p.n_links
    q, qd = x[:n], x[n:]
    return jnp.concatenate([qd, forward_dynamics(p, q, qd, tau)])


def bias_forces(p: ChainParams, q: jax.Array, qd: jax.Array) -> jax.Array:
    """n(q, q̇) of M(q) q̈ + n(q, q̇) = τ: Coriolis/centrifugal + gravity + viscous friction.

    n = b ⊙ q̇ + Sᵀ (C_φ φ̇² − g κ ⊙ sin φ) with C_φ,ab = μ_ab sin(φ_a − φ_b) (module
    docstring), i.e. exactly −M(q) · forward_dynamics(p, q, q̇, 0), without a linear solve.
    q, qd: (n,) → (n,).
    """
    check_state_dtype(p, q, qd)
    kappa, mu = _inertia_coefficients(p)
    phi = absolute_angles(p, q)
    phid = jnp.cumsum(qd)
    coriolis = (mu * jnp.sin(phi[:, None] - phi[None, :])) @ (phid**2)
    absolute = coriolis - p.gravity * kappa * jnp.sin(phi)
    # Sᵀ x: (Sᵀ x)_j = Σ_{i ≥ j} x_i (joint j moves every link beyond it).
    return p.friction * qd + jnp.cumsum(absolute[::-1])[::-1]


def kinetic_energy(p: ChainParams, q: jax.Array, qd: jax.Array) -> jax.Array:
    """T = ½ q̇ᵀ M(q) q̇ ()."""
    check_state_dtype(p, q, qd)
    phid = jnp.cumsum(qd)
    return 0.5 * phid @ mass_matrix_absolute(p, absolute_angles(p, q)) @ phid


def potential_energy(p: ChainParams, q: jax.Array) -> jax.Array:
    """V = g Σ m_i y_i of the centres of mass ()."""
    check_state_dtype(p, q)
    return p.gravity * (p.mass * com_positions(p, q)[:, 1]).sum()


def energy(p: ChainParams, x: jax.Array) -> jax.Array:
    """Total mechanical energy of x = [q, q̇] ()."""
    check_state_dtype(p, x)
    n = p.n_links
    return kinetic_energy(p, x[:n], x[n:]) + potential_energy(p, x[:n])


def clip_torque(p: ChainParams, tau: jax.Array) -> jax.Array:
    """Clip τ (n,) to ±torque_limit."""
    return jnp.clip(tau, -p.torque_limit, p.torque_limit)


def within_joint_limits(p: ChainParams, q: jax.Array) -> jax.Array:
    """() bool: every joint inside [joint_low, joint_high]."""
    check_state_dtype(p, q)
    return jnp.all((q >= p.joint_low) & (q <= p.joint_high))


# ---------------------------------------------------------------------------------------
# Impulse pushes


def generalized_impulse(
    p: ChainParams, q: jax.Array, link: int, distance: jax.Array | float, impulse: npt.ArrayLike
) -> jax.Array:
    """Jᵀ F: the joint-space impulse of a Cartesian impulse F (2,) at a link point. -> (n,)."""
    check_state_dtype(p, q)
    return point_jacobian(p, q, link, distance).T @ jnp.asarray(impulse, q.dtype)


def velocity_jump(p: ChainParams, q: jax.Array, joint_impulse: jax.Array) -> jax.Array:
    """Δq̇ = M(q)⁻¹ (Jᵀ F) for a joint-space impulse (n,) -> (n,).

    Solved in absolute coordinates: Δφ̇ = M_φ⁻¹ S⁻ᵀ (JᵀF), Δq̇ = S⁻¹ Δφ̇.
    """
    check_state_dtype(p, q)
    m_abs = mass_matrix_absolute(p, absolute_angles(p, q))
    return _to_joint_rates(spd_solve(m_abs, _to_absolute_forces(joint_impulse)))


def push_velocity_jump(
    p: ChainParams, q: jax.Array, link: int, distance: jax.Array | float, impulse: npt.ArrayLike
) -> jax.Array:
    """Δq̇ (n,) caused by an impulse F (2,) (N·s) at ``distance`` along ``link``."""
    check_state_dtype(p, q)
    return velocity_jump(p, q, generalized_impulse(p, q, link, distance, impulse))


# ---------------------------------------------------------------------------------------
# Presets of the thesis


def two_link_balancer(dtype: DTypeLike | None = None) -> ChainParams:
    """2-link humanoid balancer, ankle (link 0) and hip (link 1). Thesis Ch. 7 and Ch. 10.

    Given: l_i = 1 m, m_i = 35 kg, hip ±500 N·m, ankle ±70 N·m (Ch. 7); valid ranges
    ankle φ₁ ∈ [−0.4, 0.8], hip φ₂ ∈ [−0.1, 1.6] rad (Ch. 10; Ch. 7 prints
    [−0.8, 0.4] and [−0.1, 1.5]). **Chosen** (not in the texts): centre of mass mid-link,
    uniform-rod inertia m l²/12, g = 9.81, no friction. The texts count forward lean and hip
    flexion as positive; with this module's counter-clockwise-positive angles that is a
    robot facing −x, so a push "from behind" is an impulse along −x.

    dtype: float dtype of the chain; default: JAX's default float, float64 under
    ``jax_enable_x64``.
    """
    return make_chain(
        length=[1.0, 1.0],
        mass=[35.0, 35.0],
        torque_limit=[70.0, 500.0],
        joint_low=[-0.4, -0.1],
        joint_high=[0.8, 1.6],
        dtype=dtype,
    )


# 4-link segment constants fitted by scripts/fit_balance4.py (see four_link_balancer).
FOUR_LINK_LENGTH = (0.63954, 0.359177, 0.559283, 1.1704)
FOUR_LINK_MASS = (6.89493, 17.3318, 38.0046, 7.76862)
FOUR_LINK_COM = (0.255816, 0.215506, 0.528209, 0.70224)
FOUR_LINK_INERTIA = (0.176257, 0.139747, 4.27959, 2.15495)


def four_link_balancer(dtype: DTypeLike | None = None) -> ChainParams:
    """4-link humanoid balancer: ankle, knee, hip, shoulder (links 0–3). Thesis Ch. 8/10.

    Given (Ch. 8, after Atkeson & Stephens 2007): 70 kg and 2 m in total; torque limits
    arm ±250, hip ±500, knee ±500, ankle ±70 N·m; valid ranges (Table 8.6) arm [−0.6, 3.0],
    hip [−2.0, 0.1], knee [−0.05, 2.5], ankle [−0.8, 0.8] rad. Here the links are in chain
    order (ankle, knee, hip, arm), the reverse of Table 8.6.

    **Chosen** (the texts give no segment data): the constants ``FOUR_LINK_*`` above, from
    ``scripts/fit_balance4.py``, which fits segment lengths, masses, centres of mass and
    inertias, within anthropometric bounds and with 70 kg in total and 2 m from ankle to
    shoulder, to the joint-velocity jumps of Table 8.6 for a shoulder push. The arm hangs
    down at q = 0 (joint offset π), so q = 0 is the upright posture x_r. Table 8.6's signs
    (hip flexion negative, knee flexion positive, arm raised positive) are this module's
    counter-clockwise-positive angles for a robot facing +x; a push "from behind" is an
    impulse along +x at the shoulder (the end of link 2). g = 9.81, no friction.

    dtype: float dtype of the chain; default: JAX's default float, float64 under
    ``jax_enable_x64``.
    """
    return make_chain(
        length=FOUR_LINK_LENGTH,
        mass=FOUR_LINK_MASS,
        com=FOUR_LINK_COM,
        inertia=FOUR_LINK_INERTIA,
        offset=[0.0, 0.0, 0.0, np.pi],
        torque_limit=[70.0, 500.0, 500.0, 250.0],
        joint_low=[-0.8, -0.05, -2.0, -0.6],
        joint_high=[0.8, 2.5, 0.1, 3.0],
        dtype=dtype,
    )
