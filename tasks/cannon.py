"""Task ``cannon``: hit a target at distance d under a wind force f (thesis Ch. 10, §10.5).

The situation s₀ = [d, f] is drawn at reset, d ~ U[0, 10] m, f ~ U[0, 1] N. The action
w = [α, v], α ∈ [0, π/2], v ∈ [0, 10] m/s, is the launch command; it is used at the first
step only (the ball then flies ballistically; later actions are ignored), which makes the
task a one-decision episode as in the thesis' one-step formulation. Reward (Ch. 10):
r = −20 (x_impact − d)² at impact, which ends the episode. State x = [p_x, p_y, v_x, v_y];
observation [x, d, f]. Dynamics and the closed-form impact are in
:mod:`mpjax.dynamics.cannon` (the tests check that the rollout reproduces it).

**Chosen:** dt = 0.01 s and a horizon of 220 steps (the longest flight is 2v/g ≈ 2.04 s);
the impact time within a step is solved exactly (the acceleration is constant), so the
impact point equals the closed form up to rounding.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from mpjax._struct import config_dataclass, pytree_dataclass, static_field
from mpjax.dynamics import cannon as dyn
from mpjax.task import AnalyticTask, TaskConfig, TaskEntry


@config_dataclass
class CannonConfig(TaskConfig):
    horizon: int = 220
    dt: float = 0.01


@pytree_dataclass
class CannonParams:
    mass: jax.Array
    gravity: jax.Array
    hit_weight: jax.Array
    distance_low: jax.Array
    distance_high: jax.Array
    wind_low: jax.Array
    wind_high: jax.Array
    action_low: jax.Array  # [α, v]
    action_high: jax.Array


def default_params(config: CannonConfig) -> CannonParams:
    c = lambda v: jnp.asarray(v, config.jnp_dtype)  # noqa: E731
    return CannonParams(
        mass=c(1.0),
        gravity=c(9.81),
        hit_weight=c(20.0),
        distance_low=c(0.0),
        distance_high=c(10.0),
        wind_low=c(0.0),
        wind_high=c(1.0),
        action_low=c([0.0, 0.0]),
        action_high=c([jnp.pi / 2, 10.0]),
    )


@pytree_dataclass
class Cannon(AnalyticTask):
    name = "cannon"
    state_dim = 4
    action_dim = 2
    context_dim = 2
    config: CannonConfig = static_field()
    params: CannonParams

    def initial(self, key):
        p = self.params
        kd, kf = jax.random.split(key)
        d = jax.random.uniform(kd, (), self.dtype, p.distance_low, p.distance_high)
        f = jax.random.uniform(kf, (), self.dtype, p.wind_low, p.wind_high)
        return jnp.zeros((4,), self.dtype), jnp.stack([d, f])

    def transition(self, key, state, u):
        p, dt = self.params, self.config.dt
        target, wind = state.context[0], state.context[1]
        launch_velocity = u[1] * jnp.stack([jnp.cos(u[0]), jnp.sin(u[0])])
        velocity = jnp.where(state.t == 0, launch_velocity, state.x[2:])
        x = jnp.concatenate([state.x[:2], velocity])
        x_next = self.advance(lambda s, _: dyn.derivative(p.mass, p.gravity, wind, s), x, u)
        hit = x_next[1] <= 0.0
        tau = jnp.minimum(dyn.time_to_ground(x[1], x[3], p.gravity), dt)
        impact_x = x[0] + x[2] * tau + 0.5 * (wind / p.mass) * tau**2
        landed = jnp.stack([impact_x, 0.0, x[2] + wind / p.mass * tau, x[3] - p.gravity * tau])
        x_next = jnp.where(hit, landed.astype(x.dtype), x_next)
        reward = jnp.where(hit, -p.hit_weight * (impact_x - target) ** 2, 0.0)  # thesis Ch. 10
        return x_next, reward, hit

    def validate_params(self):
        p = self.params
        for name in ("distance", "wind"):
            lo, hi = float(getattr(p, f"{name}_low")), float(getattr(p, f"{name}_high"))
            if lo > hi:
                raise ValueError(f"{name}_low={lo} must be <= {name}_high={hi}")


ENTRY = TaskEntry(
    name=Cannon.name,
    task_cls=Cannon,
    config_cls=CannonConfig,
    default_params=default_params,
    description="cannon ball with wind, thesis Ch. 10 (w = [α, v], s₀ = [d, f], r = −20 (x − d)²)",
)
