"""Tasks ``puddle-2d`` and ``puddle-3d``: the dynamic puddle worlds of thesis Ch. 4.

A point mass (m = 1 kg) in k ∈ {2, 3} dimensions, pushed by a force a ∈ [−2, 2]^k N
(Ch. 4), must reach a goal while avoiding puddles. State x = [p (k), v (k)]; positions in
[0, 1], velocities clipped to [−1, 1]; dt = 0.1 s; horizon 50 steps (Ch. 4). Whenever the
mass is about to leave the area, its position stays in the box, the velocities are set to
zero and an extra reward of −5 is given (Ch. 4). Dynamics: semi-implicit Euler of
:func:`mpjax.dynamics.point_mass.box_step`.

Reward: r = −c₁‖p − g‖² − c₂‖a‖² − c_p Σ_i depth_i(p) − 5·[left the area], the quadratic
form of Ch. 4 plus the puddle and boundary penalties.

**Reconstructed** (the thesis gives no geometry, goal, start or penalty; its 2-D layout was
only in a lost figure). The puddles are Sutton's (1996) two capsules of radius 0.1 around
the segments (0.1, 0.75)–(0.45, 0.75) and (0.45, 0.4)–(0.45, 0.8); depth_i = max(0,
0.1 − distance to segment i) and c_p = 40 (one step through a puddle's core costs 4,
more than the largest distance cost per step, 2). The predefined start (0.25, 0.6) lies in
the pocket the two puddles form, so the direct route to the goal (0.9, 0.9) crosses a
puddle and the good route goes below the vertical puddle. In 3-D the puddles are extruded
along z (their depth depends on x and y only), the start is (0.25, 0.6, 0.1) and the goal
(0.9, 0.9, 0.9). c₁ = 1, c₂ = 0.01. Random starts: positions ~ U[0, 1]^k, zero velocity.
Episodes do not end at the goal (the quadratic reward makes staying there optimal).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from mpjax._checks import check_choice
from mpjax._struct import config_dataclass, pytree_dataclass, static_field
from mpjax.dynamics import point_mass
from mpjax.task import AnalyticTask, TaskConfig, TaskEntry

STARTS = ("default", "random")
PUDDLE_SEGMENTS = ((0.1, 0.75, 0.45, 0.75), (0.45, 0.4, 0.45, 0.8))  # (x0, y0, x1, y1)
PUDDLE_RADIUS = 0.1
BOUNDARY_PENALTY = 5.0  # thesis Ch. 4


@config_dataclass
class PuddleConfig(TaskConfig):
    horizon: int = 50
    dt: float = 0.1
    integrator: str = "semi_implicit_euler"
    n_dims: int = 2
    start: str = "default"

    def validate(self) -> None:
        super().validate()
        check_choice("n_dims", self.n_dims, (2, 3))
        check_choice("start", self.start, STARTS)
        if self.integrator != "semi_implicit_euler" or self.substeps != 1:
            raise ValueError(
                f"integrator={self.integrator!r}, substeps={self.substeps!r}: the puddle worlds "
                "use the thesis' clipped semi-implicit Euler step only ('semi_implicit_euler', 1)"
            )


@pytree_dataclass
class PuddleParams:
    mass: jax.Array
    goal: jax.Array  # (k,)
    start: jax.Array  # (k,)
    puddle_segments: jax.Array  # (P, 4)
    puddle_radius: jax.Array
    c1: jax.Array
    c2: jax.Array
    puddle_penalty: jax.Array
    boundary_penalty: jax.Array
    vel_limit: jax.Array
    action_low: jax.Array
    action_high: jax.Array


def default_params(config: PuddleConfig) -> PuddleParams:
    dt, k = config.jnp_dtype, config.n_dims
    c = lambda v: jnp.asarray(v, dt)  # noqa: E731
    return PuddleParams(
        mass=c(1.0),
        goal=c([0.9] * k),
        start=c([0.25, 0.6, 0.1][:k]),
        puddle_segments=c(PUDDLE_SEGMENTS),
        puddle_radius=c(PUDDLE_RADIUS),
        c1=c(1.0),
        c2=c(0.01),
        puddle_penalty=c(40.0),
        boundary_penalty=c(BOUNDARY_PENALTY),
        vel_limit=c(1.0),
        action_low=c([-2.0] * k),
        action_high=c([2.0] * k),
    )


def puddle_depth(segments: jax.Array, radius: jax.Array, xy: jax.Array) -> jax.Array:
    """Σ_i max(0, r − dist(xy, segment_i)) for segments (P, 4), xy (2,) -> ()."""
    a, b = segments[:, :2], segments[:, 2:]
    ab = b - a
    s = jnp.clip(((xy[None, :] - a) * ab).sum(-1) / (ab * ab).sum(-1), 0.0, 1.0)
    closest = a + s[:, None] * ab
    dist = jnp.sqrt(((xy[None, :] - closest) ** 2).sum(-1))
    return jnp.maximum(radius - dist, 0.0).sum()


@pytree_dataclass
class PuddleWorld(AnalyticTask):
    config: PuddleConfig = static_field()
    params: PuddleParams

    @property
    def name(self):
        return f"puddle-{self.config.n_dims}d"

    @property
    def state_dim(self):
        return 2 * self.config.n_dims

    @property
    def action_dim(self):
        return self.config.n_dims

    def initial(self, key):
        k = self.config.n_dims
        random = self.config.start == "random"
        pos = jax.random.uniform(key, (k,), self.dtype) if random else self.params.start
        return jnp.concatenate([pos, jnp.zeros((k,), self.dtype)]), self.zeros_context()

    def transition(self, key, state, u):
        p, k = self.params, self.config.n_dims
        x_next, left = point_mass.box_step(state.x, u, self.config.dt, p.mass, 0.0, 1.0, p.vel_limit)
        pos = state.x[:k]
        depth = puddle_depth(p.puddle_segments, p.puddle_radius, pos[:2])
        reward = (
            -p.c1 * ((pos - p.goal) ** 2).sum()
            - p.c2 * (u**2).sum()  # thesis Ch. 4
            - p.puddle_penalty * depth
            - p.boundary_penalty * left
        )
        return x_next, reward, jnp.zeros((), bool)


ENTRY_2D = TaskEntry(
    name="puddle-2d",
    task_cls=PuddleWorld,
    config_cls=PuddleConfig,
    default_params=default_params,
    description="dynamic puddle world, 2-D point mass, thesis Ch. 4 (|F| ≤ 2, dt 0.1; reconstructed puddles)",
    config_defaults={"n_dims": 2},
)
ENTRY_3D = TaskEntry(
    name="puddle-3d",
    task_cls=PuddleWorld,
    config_cls=PuddleConfig,
    default_params=default_params,
    description="dynamic puddle world, 3-D point mass, thesis Ch. 4 (|F| ≤ 2, dt 0.1; reconstructed puddles)",
    config_defaults={"n_dims": 3},
)
