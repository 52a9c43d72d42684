"""Task ``double-pendulum-swingup``: swing the fully actuated 2-link pendulum of thesis Ch. 7 up.

Thesis §7.5.1.2 / spec part 3 §7.8.2: "The lengths of the links were set to 1 m, each link had
a mass of 1 kg (located at the center of the link)"; the motion templates carry a torque for
each joint, so both joints are actuated. Everything else is left open by the text.

Dynamics: :mod:`mpjax.dynamics.nlink` with two links. Notation as there: q₁ the shoulder
angle from the **upright** vertical, q₂ the elbow angle relative to link 1 (counter-clockwise
positive), τ = (u₁, u₂) the joint torques. State x = [q₁, q₂, q̇₁, q̇₂] (the layout the motion
templates read: q = obs[:2], q̇ = obs[2:4]); q = 0 is the upright goal, q = (π, 0) hangs down.
Observation [wrap(q₁), wrap(q₂), q̇₁, q̇₂] with angles wrapped to [−π, π), so the goal is the
observation's origin and a linear balancer u = −K₁ q − K₂ q̇ acts on it directly (as in
``pendulum-swingup``, whose θ is measured from the top too).

Reward (thesis §7.5): r = −c₁·|wrap(q) − q_G|² − c₂·|u|², q_G = 0, at the pre-step state;
c₁ = 1 and c₂ = 0.005 by default (the 1-link task's convention; override with
``registry.make(..., c2=...)``).

**Chosen** where the text is silent:

* Point masses: "a mass of 1 kg located at the centre of the link" is read literally, m = 1 kg
  at 0.5 m with no rotational inertia about it (I = 0, not the uniform rod's m l²/12). The
  mass matrix stays positive definite: det M_φ = 1.25·0.25 − 0.5² cos²(φ₁ − φ₂) ≥ 0.0625.
* Torque limits |u₁| ≤ 10 N·m (shoulder), |u₂| ≤ 2.5 N·m (elbow), each ≈ 0.51 of the largest
  static gravity torque on its joint (arm horizontal and straight: shoulder 1·g·0.5 + 1·g·1.5 =
  19.62 N·m, elbow 1·g·0.5 = 4.905 N·m), the ratio of the 1-link task (|u| ≤ 5 against the
  gravity term m·g·sin θ of up to 9.81 in 0.5·m·l²·θ̈ = m·g·sin θ + u). Neither joint can
  lift the arm quasi-statically, so the swing-up must pump energy: bottom → top needs
  ΔV = g·(1·1 + 1·3) = 39.24 J, while one monotone half swing of the shoulder (Δq₁ = π) does at
  most 10·π = 31.4 J of work, the elbow adding at most 2.5 N·m per radian it travels. Measured
  (4 CMA-ES runs on open-loop torques, 20 knots per joint, until a saturated discrete LQR
  catches the arm near the top): every swing-up found first swings out to one side
  (0.8–2.1 rad), then back through the bottom and over the top from the other side, reaching
  the LQR's basin after 1.85–5.4 s (best return −242 at c₂ = 0.005); with (20, 5) N·m three of
  four runs lift the arm straight up without any reversal of q̇₁ (the best in 1.1 s).
* No friction; g = 9.81 m/s²; the chain's own ``torque_limit`` is left unlimited (the task's
  ``action_low``/``action_high`` are the limits, as in the other swing-up tasks).
* dt = 0.05 s (the flat-LAWER baseline's 50 ms); RK4 with 8 sub-steps (h = 6.25 ms). The point
  mass on a light outer link whips (|q̇₂| up to ≈ 25 rad/s in the swing-ups found, 45 rad/s
  in free falls), so one sub-step is far off. Measured against 20 sub-steps in float64: over the
  open-loop torques of a found swing-up (2.35 s, to the LQR's catch) the largest angle error is
  1.7·10⁻⁴ rad (6 sub-steps: 7.8·10⁻⁴, 4: 5.9·10⁻³, 1: 0.11), one control step errs by at most
  1.9·10⁻⁵ rad; a free swing released from horizontal (1.5 s) by 1.8·10⁻⁵ rad; with u = 0 from
  random states at rest the energy drifts over 5 s by 0.013 J median, 0.17 J worst of 64
  (0.4 % of ΔV; 6 sub-steps: 1.2 J).
* Horizon 150 steps (7.5 s, as the 1-link task); start ``"bottom"`` (q = (π, 0), at rest) or
  ``"random"`` (q₁, q₂ ~ U[−π, π), zero velocity), as ``pendulum-swingup``.

Flat-LAWER bandwidth: the text prints D = diag(6.36, 2.38, 3.18, 1.06) without the state
order. :data:`FLAT_LAWER_METRIC` reads it as (q₁, q̇₁, q₂, q̇₂), i.e. (6.36, 3.18, 2.38, 1.06) in
this task's [q, q̇] layout: then every angle is weighted tighter than every velocity, as in the
1-link task's (θ, θ̇) = (30, 3) and the acrobot's (20, 23.6 | 10, 10.5), whereas the block
reading (q₁, q₂, q̇₁, q̇₂) would weight the elbow angle (2.38) looser than the shoulder velocity
(3.18). Both readings keep each joint's angle tighter than its own velocity, so this is the more
plausible reading, not a certain one.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from mpjax._struct import config_dataclass, pytree_dataclass, static_field
from mpjax.dynamics import nlink
from mpjax.task import AnalyticTask, TaskEntry
from tasks.base import SwingupConfig, SwingupParams, wrap_angle

LENGTH = (1.0, 1.0)  # m, thesis §7.5.1.2
MASS = (1.0, 1.0)  # kg, point masses at the link centres
MAX_TORQUE = (10.0, 2.5)  # N·m, chosen (module docstring)
FLAT_LAWER_METRIC = (6.36, 3.18, 2.38, 1.06)  # thesis D, reordered to [q₁, q₂, q̇₁, q̇₂] (docstring)


@config_dataclass
class DoublePendulumConfig(SwingupConfig):
    horizon: int = 150
    dt: float = 0.05
    substeps: int = 8


def default_params(config: DoublePendulumConfig) -> SwingupParams:
    """Point masses of 1 kg mid-link on 1 m links, |u| ≤ (10, 2.5) N·m, c₁ = 1, c₂ = 0.005."""
    dtype = config.jnp_dtype
    chain = nlink.make_chain(length=LENGTH, mass=MASS, inertia=[0.0, 0.0], dtype=dtype)
    high = jnp.asarray(MAX_TORQUE, dtype)
    return SwingupParams(
        model=chain,
        c1=jnp.asarray(1.0, dtype),
        c2=jnp.asarray(0.005, dtype),
        action_low=-high,
        action_high=high,
    )


@pytree_dataclass
class DoublePendulumSwingup(AnalyticTask):
    name = "double-pendulum-swingup"
    state_dim = 4
    action_dim = 2
    config: DoublePendulumConfig = static_field()
    params: SwingupParams

    def initial(self, key):
        if self.config.start == "bottom":
            angles = jnp.array([jnp.pi, 0.0], self.dtype)
        else:
            angles = jax.random.uniform(key, (2,), self.dtype, -jnp.pi, jnp.pi)
        return jnp.concatenate([angles, jnp.zeros((2,), self.dtype)]), self.zeros_context()

    def derivative(self, x, u):
        return nlink.derivative(self.params.model, x, u)

    def outcome(self, state, u, x_next):
        p = self.params
        distance2 = (wrap_angle(state.x[:2]) ** 2).sum()  # q_G = 0
        reward = -p.c1 * distance2 - p.c2 * (u**2).sum()  # thesis §7.5: −c₁|s − s_G|² − c₂|a|²
        return reward, jnp.zeros((), bool)

    def observe_x(self, x):
        return jnp.concatenate([wrap_angle(x[:2]), x[2:]])


ENTRY = TaskEntry(
    name=DoublePendulumSwingup.name,
    task_cls=DoublePendulumSwingup,
    config_cls=DoublePendulumConfig,
    default_params=default_params,
    description="2-link pendulum swing-up, thesis Ch. 7 (1 kg point masses mid-link, 1 m; |u| ≤ (10, 2.5), dt 0.05)",
)
