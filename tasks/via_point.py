"""Task ``via-point``: the one-dimensional via-point task of thesis Ch. 8 (§8.7.1).

A point mass whose acceleration is controlled, φ̈ = u + ε with control noise
ε ~ N(0, σ²) (σ = 20; σ = 0 is the noise-free variant). State x = [φ, φ̇], start
x₀ = [0, 0]; dt = 10 ms; T = 0.5 s (50 steps). Via-point g_v = −0.2 at t_v = 300 ms,
final target g_T = 1 with zero velocity. Extrinsic cost (thesis Ch. 8):

    C(τ) = 10⁴ (φ̇_T² + 10 (g_T − φ_T)²) + 10⁵ (g_v − φ_{t=300ms})² + 5·dt·10⁻¹ Σ_t u_t²

The return is −C: each step pays −5·dt·10⁻¹·u_t² (0.005 u² at dt = 0.01), the step that
reaches t_v pays −10⁵ (g_v − φ)², and the terminal reward is −10⁴ (φ̇_T² + 10 (g_T − φ_T)²).
The control cost charges the commanded u; the noise enters only the dynamics.

**Chosen:** zero-order hold over each 10 ms step, integrated exactly (RK4 is exact for a
double integrator with constant input); the control is unbounded (the text gives no limit),
so the action bounds are ±inf.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from mpjax._checks import check_float
from mpjax._struct import config_dataclass, pytree_dataclass, static_field
from mpjax.dynamics import point_mass
from mpjax.task import AnalyticTask, TaskConfig, TaskEntry


@config_dataclass
class ViaPointConfig(TaskConfig):
    horizon: int = 50
    dt: float = 0.01
    via_time: float = 0.3

    def validate(self) -> None:
        super().validate()
        check_float("via_time", self.via_time, 0.0)  # a number before the arithmetic below
        steps = self.via_time / self.dt
        if not (0 < round(steps) <= self.horizon) or abs(steps - round(steps)) > 1e-6:
            raise ValueError(
                f"via_time={self.via_time!r} must be a positive multiple of dt={self.dt!r} "
                f"within the horizon of {self.horizon} steps"
            )

    @property
    def via_step(self) -> int:
        """Number of steps after which the state is at t_v."""
        return round(self.via_time / self.dt)


@pytree_dataclass
class ViaPointParams:
    via_goal: jax.Array
    final_goal: jax.Array
    via_weight: jax.Array
    final_weight: jax.Array
    final_position_factor: jax.Array
    control_weight: jax.Array
    control_noise_std: jax.Array
    action_low: jax.Array
    action_high: jax.Array


def default_params(config: ViaPointConfig) -> ViaPointParams:
    c = lambda v: jnp.asarray(v, config.jnp_dtype)  # noqa: E731
    return ViaPointParams(
        via_goal=c(-0.2),
        final_goal=c(1.0),
        via_weight=c(1e5),
        final_weight=c(1e4),
        final_position_factor=c(10.0),
        control_weight=c(5 * config.dt * 0.1),
        control_noise_std=c(20.0),
        action_low=c([-jnp.inf]),
        action_high=c([jnp.inf]),
    )


@pytree_dataclass
class ViaPoint(AnalyticTask):
    name = "via-point"
    state_dim = 2
    action_dim = 1
    config: ViaPointConfig = static_field()
    params: ViaPointParams

    def initial(self, key):
        return jnp.zeros((2,), self.dtype), self.zeros_context()

    def derivative(self, x, u):
        return point_mass.derivative(jnp.ones((), x.dtype), x, u)

    def applied_control(self, key, u):
        return u + self.params.control_noise_std * jax.random.normal(key, u.shape, self.dtype)

    def outcome(self, state, u, x_next):
        p = self.params
        at_via = (state.t + 1) == self.config.via_step
        via_cost = jnp.where(at_via, p.via_weight * (p.via_goal - x_next[0]) ** 2, 0.0)  # eq. 8.6 (via)
        return -p.control_weight * u[0] ** 2 - via_cost, jnp.zeros((), bool)

    def terminal_reward(self, end):
        p, x = self.params, end.final_state.x
        return -p.final_weight * (x[1] ** 2 + p.final_position_factor * (p.final_goal - x[0]) ** 2)

    def validate_params(self):
        if float(self.params.control_noise_std) < 0:
            raise ValueError(f"control_noise_std={float(self.params.control_noise_std)} must be >= 0")


ENTRY = TaskEntry(
    name=ViaPoint.name,
    task_cls=ViaPoint,
    config_cls=ViaPointConfig,
    default_params=default_params,
    description="1-D via-point task, thesis Ch. 8 (φ̈ = u + N(0, 20²), via −0.2 at 0.3 s, goal 1 at 0.5 s)",
)
