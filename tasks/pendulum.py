"""Task ``pendulum-swingup``: swing the pendulum of thesis Ch. 4/7 up from the bottom.

Dynamics: :mod:`mpjax.dynamics.pendulum` (0.5·m·l²·θ̈ = m·g·sin θ + u, θ from the top).
State x = [θ, θ̇]; observation [wrap(θ), θ̇]; action u ∈ [−5, 5] N·m; dt = 0.05 s;
horizon 150 steps (7.5 s, the Ch. 4 episode length).

Reward (thesis Ch. 4): r = −c₁·wrap(θ)² − c₂·u², the goal s_G being the top, θ = 0.
c₂ ∈ {0.005, 0.025} (Ch. 4) and 0.075 (Ch. 7); default 0.005.

**Chosen** where the thesis is silent (spec part 1 §3.9–3.10): c₁ = 1; the distance
covers the angle only ("distance to the goal position"), wrapped to [−π, π); g = 9.81;
RK4 with one sub-step; no velocity limit; start ``"bottom"`` (θ = π, θ̇ = 0) or
``"random"`` (θ ~ U[−π, π), θ̇ = 0) for the random-start episodes of the data collection.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from mpjax._struct import config_dataclass, pytree_dataclass, static_field
from mpjax.dynamics import pendulum as dyn
from mpjax.task import AnalyticTask, TaskEntry
from tasks.base import SwingupConfig, SwingupParams, swingup_params, wrap_angle


@config_dataclass
class PendulumConfig(SwingupConfig):
    horizon: int = 150
    dt: float = 0.05


def default_params(config: PendulumConfig) -> SwingupParams:
    """m = l = 1, |u| ≤ 5, c₁ = 1 (chosen), c₂ = 0.005 (thesis Ch. 4)."""
    return swingup_params(dyn.default_params(config.jnp_dtype), config.jnp_dtype, max_torque=5.0, c1=1.0, c2=0.005)


@pytree_dataclass
class PendulumSwingup(AnalyticTask):
    name = "pendulum-swingup"
    state_dim = 2
    action_dim = 1
    config: PendulumConfig = static_field()
    params: SwingupParams

    def initial(self, key):
        if self.config.start == "bottom":
            theta = jnp.asarray(jnp.pi, self.dtype)
        else:
            theta = jax.random.uniform(key, (), self.dtype, -jnp.pi, jnp.pi)
        return jnp.stack([theta, jnp.zeros((), self.dtype)]), self.zeros_context()

    def derivative(self, x, u):
        return dyn.derivative(self.params.model, x, u)

    def outcome(self, state, u, x_next):
        p = self.params
        reward = -p.c1 * wrap_angle(state.x[0]) ** 2 - p.c2 * u[0] ** 2  # thesis Ch. 4
        return reward, jnp.zeros((), bool)

    def observe_x(self, x):
        return jnp.stack([wrap_angle(x[0]), x[1]])


ENTRY = TaskEntry(
    name=PendulumSwingup.name,
    task_cls=PendulumSwingup,
    config_cls=PendulumConfig,
    default_params=default_params,
    description="pendulum swing-up, thesis Ch. 4/7 (0.5 m l² θ̈ = m g sin θ + u, |u| ≤ 5, dt 0.05)",
)
