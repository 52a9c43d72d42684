r"""Balance control with kinematic synergies, and the online pseudo-inverse baseline (thesis §6.3, §6.4.4).

Spec ``thesis_part2_dmp_synergies.md`` §2.5, §2.9, §5 items 12–14.

Notation: y = mCoP (2,) the measured centre of pressure in the support-polygon (SP) frame
(x forward, z lateral; m), ỹ(t) its reference, e = ỹ − y (6.6), s = (s_x, s_z) the synergy
parameters, Δt_c the control step (8 ms), k = (k_x, k_z) the SP half extents.

**Synergy control** (:class:`SynergyBalance`, a stateful policy of :mod:`mpjax.rollout`): two
independent PD loops on ṡ (eq. 6.7 with K_I = 0; the plant s → y is the integrator
P(z) = K/(z − 1) of eq. 6.5),

    ṡ_a = K_P e_a + K_D (e_a − e_a,prev)/Δt_c,     s_a ← clip(s_a + Δt_c ṡ_a, −1, 1),
    q_target = q_prog(t) + mask ⊙ (Δq_x(s_x) + Δq_z(s_z)),

with q_prog(t) the task's joint program (q_init with, e.g., moving arms or a kick) and ``mask``
the joints under synergy control (all 12 leg joints; DS-KS switches off the lifted leg's).
Choices (spec §5 items 12–13): e in **metres** (K_P = 80 then gives the loop pole
1 − k_x Δt_c K_P ≈ 0.97, a 0.26 s time constant; in cm it would be unstable), backward-
difference derivative with e_prev = e at the first step (no derivative kick), explicit Euler
integration of s, s saturated at the SP borders ±1 (no wind-up: the clipped s is the state).
With ``enabled = 0`` s stays at s₀: the open-loop robot of E1/E2.

**Online JPI** (:class:`OnlineJPI`, the baseline of E4): every control step one damped
pseudo-inverse step of the same leg joints on the stacked rows [pCoM (2); torso rotation (3);
the right foot's pose relative to the left (6)] of the commanded posture, with the pCoM row
asking for the PD loop's change k ⊙ Δt_c (K_P e + K_D ė) (the same loop gain as the synergy
loop: Δy = k Δs) and the other rows for their drift back to zero. It is the offline
construction's step 1 and step 2 solved together, every 8 ms, on both outputs at once (no
superposition).

References: G. Neumann, PhD thesis (2012), Ch. 6; Hauser et al., Humanoids 2007.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from mpjax._struct import pytree_dataclass
from mpjax.primitives import synergies as ks

FILTER_TAU = 0.0  # s, the optional mCoP low-pass (module docstring); off by default


@pytree_dataclass
class BalanceParams:
    """What a balance controller is given (any leaf may carry a batch axis in ``rollout_batch``).

    Attributes:
      synergies: the :class:`~mpjax.primitives.synergies.Synergies` (Φ_x, Φ_z).
      gains: (2,) (K_P, K_D).
      reference: (T, 2) ỹ(t) in the SP frame (m), one row per control step.
      program: (T, n) the joint program q_prog(t) the synergy offsets are added to.
      mask: (n,) 1 at the joints under synergy control, 0 elsewhere.
      s0: (2,) the initial synergy parameters.
      enabled: () 1 closes the loop, 0 holds s at s₀ (open loop).
      half_extent: (2,) k (m), for the JPI's Δy = k Δs.
    """

    synergies: ks.Synergies
    gains: jax.Array
    reference: jax.Array
    program: jax.Array
    mask: jax.Array
    s0: jax.Array
    enabled: jax.Array
    half_extent: jax.Array


@pytree_dataclass
class BalanceState:
    """s (2,), the filtered mCoP (2,), the previous error e_prev (2,), and the commanded
    posture q (n,) (the JPI's)."""

    s: jax.Array
    cop: jax.Array
    e_prev: jax.Array
    q: jax.Array


def _filtered(cop_prev: jax.Array, obs: jax.Array, dt: float, tau: float) -> jax.Array:
    """First-order low-pass of the mCoP (the observation's first two entries)."""
    return cop_prev + (dt / (tau + dt)) * (obs[:2] - cop_prev)


def _error(params: BalanceParams, cop: jax.Array, t: jax.Array) -> jax.Array:
    ref = params.reference[jnp.clip(t, 0, params.reference.shape[0] - 1)]
    return ref - cop  # eq. 6.6


def _row(params: BalanceParams, t: jax.Array) -> jax.Array:
    return params.program[jnp.clip(t, 0, params.program.shape[0] - 1)]


@dataclasses.dataclass(frozen=True)
class SynergyBalance:
    """The synergy PD loop (module docstring) as a stateful policy.

    Observation: (O,) starting with the mCoP (2,) in the SP frame. Action: (n,) joint targets.
    """

    dt: float = 0.008
    tau: float = FILTER_TAU

    def init(self, key: jax.Array, params: BalanceParams, obs: jax.Array) -> BalanceState:
        e = _error(params, obs[:2], jnp.zeros((), jnp.int32))
        return BalanceState(s=params.s0, cop=obs[:2], e_prev=e, q=params.synergies.q_init)

    def act(self, params: BalanceParams, state: BalanceState, obs: jax.Array, t: jax.Array, key: jax.Array):
        cop = _filtered(state.cop, obs, self.dt, self.tau)
        e = _error(params, cop, t)
        kp, kd = params.gains[0], params.gains[1]
        s_dot = kp * e + kd * (e - state.e_prev) / self.dt  # eq. 6.7, K_I = 0
        s = jnp.clip(state.s + params.enabled * self.dt * s_dot, -1.0, 1.0)
        syn = params.synergies
        offsets = ks.offset(syn, 0, s[0], clip=True) + ks.offset(syn, 1, s[1], clip=True)
        q = _row(params, t) + params.mask * offsets
        return q, BalanceState(s=s, cop=cop, e_prev=e, q=q), {"s": s, "error": e}


@dataclasses.dataclass(frozen=True)
class OnlineJPI:
    """The online Jacobian pseudo-inverse baseline (module docstring) as a stateful policy.

    ``config`` is the double-support :class:`~mpjax.primitives.synergies.SynergyConfig` (its
    joints, closure joints and damping); the kinematic model comes in ``params`` via
    :class:`JPIParams`.
    """

    config: ks.SynergyConfig
    dt: float = 0.008
    tau: float = FILTER_TAU

    def init(self, key: jax.Array, params: JPIParams, obs: jax.Array) -> BalanceState:
        base = params.balance
        e = _error(base, obs[:2], jnp.zeros((), jnp.int32))
        return BalanceState(s=base.s0, cop=obs[:2], e_prev=e, q=base.synergies.q_init)

    def act(self, params: JPIParams, state: BalanceState, obs: jax.Array, t: jax.Array, key: jax.Array):
        base = params.balance
        cop = _filtered(state.cop, obs, self.dt, self.tau)
        e = _error(base, cop, t)
        kp, kd = base.gains[0], base.gains[1]
        dy = base.enabled * base.half_extent * self.dt * (kp * e + kd * (e - state.e_prev) / self.dt)
        q = jpi_step(params.model, self.config, base.synergies, state.q, dy)
        program = _row(base, t)
        target = jnp.where(base.mask > 0, q, program)
        return target, BalanceState(s=state.s, cop=cop, e_prev=e, q=q), {"s": state.s, "error": e}


@pytree_dataclass
class JPIParams:
    """The online JPI's parameters: the balance loop's and the kinematic ``model`` (mjx.Model)."""

    balance: BalanceParams
    model: Any


def jpi_step(model: Any, config: ks.SynergyConfig, syn: ks.Synergies, q: jax.Array, dy: jax.Array) -> jax.Array:
    """One online pseudo-inverse step from the commanded posture ``q`` (n,) asking the pCoM to
    move by ``dy`` (2,) m with the torso upright and the right foot where it is at q_init."""
    robot = config.robot
    f0 = ks.frames(model, robot, syn.q_init)
    joints = np.asarray(config.joints)

    def rows(q):
        f = ks.frames(model, robot, q)
        return jnp.concatenate(
            [
                (f["com"] - syn.origin)[:2],
                ks.vee_skew(f["torso"]),
                f["right_pos"] - f0["right_pos"],
                ks.vee_skew(f["right_rot"] @ f0["right_rot"].T),
            ]
        )

    now = rows(q)
    goal = jnp.concatenate([now[:2] + dy, jnp.zeros((9,), q.dtype)])
    jac = jax.jacfwd(rows)(q)[:, joints]
    return q.at[joints].add(ks.damped_pinv_step(jac, goal - now, config.damping, config.max_step))
