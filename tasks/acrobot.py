"""Task ``acrobot-swingup``: swing the acrobot of thesis Ch. 4 up to the upright posture.

Dynamics: :mod:`mpjax.dynamics.acrobot` (Sutton & Barto, m = 1 kg, l = 0.5 m, torque at the
elbow). State x = [θ₁, θ₂, θ̇₁, θ̇₂] (θ₁ = 0 hangs down); observation with both angles
wrapped to [−π, π); action τ ∈ [−5, 5] N·m; dt = 0.1 s; horizon 100 steps (Ch. 4).

Reward (thesis Ch. 4): r = −c₁·|s − s_G|² − c₂·τ² with s_G the upright posture
θ₁ = π, θ₂ = 0.

**Chosen** where the thesis is silent (spec part 1 §3.9–3.10, §5): c₁ = 1 and c₂ = 0.005
(the pendulum's value); the distance covers the angles only, wrapped; RK4 with 4 sub-steps
(the links are light and fast); Sutton & Barto's velocity limits after every step; start
``"bottom"`` (all zero) or ``"random"`` (both angles ~ U[−π, π), zero velocity). The state
ordering (θ₁, θ₂, θ̇₁, θ̇₂) is the one the bandwidth D = diag(20, 23.6, 10, 10.5) most
plausibly refers to. ``angle_origin="goal"`` observes θ₁ − π instead (the goal at 0, the wrap at
the bottom; the default ``"bottom"`` puts the goal on the wrap): a reading tested by
``scripts/lawer_variants.py``, not the study's default.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from mpjax._checks import check_choice
from mpjax._struct import config_dataclass, pytree_dataclass, static_field
from mpjax.dynamics import acrobot as dyn
from mpjax.task import AnalyticTask, TaskEntry
from tasks.base import SwingupConfig, SwingupParams, swingup_params, wrap_angle


@config_dataclass
class AcrobotConfig(SwingupConfig):
    horizon: int = 100
    dt: float = 0.1
    substeps: int = 4
    clip_velocity: bool = True
    # the observed θ₁'s origin: "bottom" (hanging down, Sutton & Barto) or "goal" (θ₁ − π: the
    # upright goal at 0 and the wrap at the bottom, as the pendulum's θ from the top)
    angle_origin: str = "bottom"

    def validate(self) -> None:
        super().validate()
        check_choice("angle_origin", self.angle_origin, ANGLE_ORIGINS)


ANGLE_ORIGINS = ("bottom", "goal")


def default_params(config: AcrobotConfig) -> SwingupParams:
    """Thesis constants, |τ| ≤ 5; c₁ = 1 and c₂ = 0.005 (chosen)."""
    return swingup_params(dyn.default_params(config.jnp_dtype), config.jnp_dtype, max_torque=5.0, c1=1.0, c2=0.005)


@pytree_dataclass
class AcrobotSwingup(AnalyticTask):
    name = "acrobot-swingup"
    state_dim = 4
    action_dim = 1
    config: AcrobotConfig = static_field()
    params: SwingupParams

    def initial(self, key):
        if self.config.start == "bottom":
            angles = jnp.zeros((2,), self.dtype)
        else:
            angles = jax.random.uniform(key, (2,), self.dtype, -jnp.pi, jnp.pi)
        return jnp.concatenate([angles, jnp.zeros((2,), self.dtype)]), self.zeros_context()

    def derivative(self, x, u):
        return dyn.derivative(self.params.model, x, u)

    def constrain(self, x):
        if not self.config.clip_velocity:
            return x
        limit = jnp.array([dyn.MAX_VEL_1, dyn.MAX_VEL_2], x.dtype)  # Sutton & Barto's limits
        return jnp.concatenate([x[:2], jnp.clip(x[2:], -limit, limit)])

    def outcome(self, state, u, x_next):
        p, x = self.params, state.x
        distance2 = wrap_angle(x[0] - jnp.pi) ** 2 + wrap_angle(x[1]) ** 2
        reward = -p.c1 * distance2 - p.c2 * u[0] ** 2  # thesis Ch. 4
        return reward, jnp.zeros((), bool)

    def observe_x(self, x):
        shift = jnp.array([jnp.pi if self.config.angle_origin == "goal" else 0.0, 0.0], x.dtype)
        return jnp.concatenate([wrap_angle(x[:2] - shift), x[2:]])


ENTRY = TaskEntry(
    name=AcrobotSwingup.name,
    task_cls=AcrobotSwingup,
    config_cls=AcrobotConfig,
    default_params=default_params,
    description="acrobot swing-up, thesis Ch. 4 (Sutton & Barto, m 1, l 0.5, |τ| ≤ 5, dt 0.1)",
)
