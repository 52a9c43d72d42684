r"""Grasp attempts in MJX: the task (a grasp scene under the rollout engine), the committed
demonstration, hand-designed grasps, and one call that runs a batch of attempts with the reactive
controller (:mod:`mpjax.grasping.controller`).

Kroemer, Detry, Piater, Peters (2010), Sec. 3.2 and 4.2; spec ``grasping_cgb_reactive.md`` §3.6,
§8.3 (reward, noise) and §8.4 (scene).

**Task** (:class:`GraspTask`): the scene's ``mjx.Model`` stepped at 2 ms, controlled every
``frame_skip`` = 5 steps (10 ms, the controller's ``dt``); no reward of its own (the attempt's
reward is the controller's outcome, read after the lift). A reset starts the hand at
``HAND_START`` (palm down, spread 0) with every flex at the demonstration's start
(:data:`START_FLEX`, distal joints at a third of it) and places the object at its nominal pose
moved by the placement noise (spec §8.3 item 16): x, y ± U(0.01), yaw ± U(5°). The observation
is the controller's (:func:`mpjax.grasping.controller.observation`); its contact flags are read
from the contacts MJX found in the last physics step of the control step (a contact shorter than
10 ms between two control steps is missed; the closing and lifting contacts last seconds).

**Demonstration** (:func:`synthetic_demonstration`, committed as ``tasks/assets/grasp_demo.csv``
by ``scripts/make_grasp_demo.py``; the paper's was one VICON recording of a human grasp, spec §3.2):
τ_T = 2 s, in the demonstration's task frame (x_p against the approach, y_p towards the goal):
the hand comes 0.25 m along the approach and 0.15 m sideways, the sideways part finishing by
65 % of the movement and the approach at its end (both minimum jerk: "the Y_p and Z_p DMPs reach
their goal before the X_p primitive", §3.4a); Z_p stays 0. The fingers (one demo curve for all
three) start at 0.3 rad, open to 0.05 rad by 60 % (the maximum aperture of a human reach comes at
60–70 % of it) and close to 0.8 rad at the end, the demonstrated preshape. :func:`demonstration`
imitates it (amplitude-form DMP, ridge).

**Designed grasps** (:data:`DESIGNED_GRASPS`, spec §8.1 item 6): a few plausible hand poses per
object in the object frame, from which the learner's demonstrations are drawn by perturbation
(:func:`perturbed_grasps`): the box from above across its 7 cm width, the can by its arched
handle and around its body from the side, the paddle at its handle and at its rim. Without
clutter and without perturbation (16 attempts each, placement and perception noise on, the
reactive controller; session-10 check) the designed grasps lift the box in 100 % of the
attempts (mean reward 0.78), the can in 50 % (0.17; its handle grasp slips on the arch) and
the paddle in 88 % (0.38; the handle grasp 0.55–0.98, the rim pinch ≈ 0.03). The perturbation
is the spec's lower end, 1 cm and 10° (§8.1 item 6 proposes 1–3 cm, 10–20°): at 2 cm and 15°
a quarter of the perturbed box grasps still lift the box (without clutter) and, in clutter,
every one of the 7 demonstrations of a quick run scored 0, which leaves the learner's GP
nothing to climb.

References: O. Kroemer, R. Detry, J. Piater, J. Peters, "Combining active learning and reactive
control for robot grasping", Robotics and Autonomous Systems 58 (2010) 1105–1116.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.spatial.transform import Rotation as JaxRotation
from scipy.spatial.transform import Rotation

from mpjax import rollout as engine
from mpjax import sim
from mpjax._struct import pytree_dataclass, static_field
from mpjax.grasping import controller, edges, reactive
from mpjax.primitives import dmp
from tasks import grasp_scene

DEMO_PATH = Path(__file__).parent / "assets" / "grasp_demo.csv"
DEMO_DT = 0.01
DEMO_TAU = 2.0
START_FLEX = 0.3
PLACEMENT_POS = 0.01
PLACEMENT_YAW = math.radians(5.0)
FINGER_DETRACTOR_SCALE = 40.0  # ρ, rad/s²: ρ/4 over the DMP's stiffness α_zβ_z/τ² ≈ 39 s⁻² opens ~0.25 rad at an edge
REACH_DETRACTOR_SCALE = 0.05  # ϱ, m²/s²: a peak push of ϱe^{−½}/σ_d ≈ 1 m/s², ≈ 2.6 cm against that stiffness


# ---------------------------------------------------------------------------------------------
# The task


@pytree_dataclass
class GraspTask(sim.MjxTask):
    """A grasp scene under the rollout engine (module docstring). Build with :func:`make_task`."""

    ids: grasp_scene.SceneIds = static_field(default=None)
    clutter_mask: jax.Array = None  # (ngeom,) bool lookup tables of the contact flags
    finger_masks: jax.Array = None  # (3, ngeom)
    object_mask: jax.Array = None
    palm_mask: jax.Array = None
    support_mask: jax.Array = None
    hand_mask: jax.Array = None
    placement_pos: jax.Array = None  # () m, the half-width of the uniform placement noise in x and y
    placement_yaw: jax.Array = None  # () rad, the same for the yaw

    @property
    def obs_dim(self) -> int:
        # fixed by the controller's layout (not by tracing a reset, which a model batched over
        # scenes, ``scene_batch``, cannot do outside the rollout's vmap)
        return controller.OBS_SIZE

    def initial(self, key):
        ids = self.ids
        qpos = jnp.asarray(self.model.qpos0, self.dtype)
        qpos = qpos.at[jnp.asarray(ids.flex_qpos)].set(START_FLEX)
        qpos = qpos.at[jnp.asarray(ids.distal_qpos)].set(START_FLEX * grasp_scene.DIST_RATIO)
        k_xy, k_yaw = jax.random.split(key)
        dxy = self.placement_pos * jax.random.uniform(k_xy, (2,), self.dtype, -1.0, 1.0)
        dyaw = self.placement_yaw * jax.random.uniform(k_yaw, (), self.dtype, -1.0, 1.0)
        a = ids.object_qpos
        qpos = qpos.at[a : a + 2].add(dxy)
        turned = JaxRotation.from_euler("z", dyaw) * JaxRotation.from_quat(jnp.roll(qpos[a + 3 : a + 7], -1))
        qpos = qpos.at[a + 3 : a + 7].set(jnp.roll(turned.as_quat(), 1).astype(self.dtype))  # MuJoCo: w first
        return qpos, jnp.zeros((self.model.nv,), self.dtype), jnp.zeros((0,), self.dtype)

    def _flags(self, data) -> jax.Array:
        c, active = sim.contact_slots(data)
        g1, g2 = c.geom1, c.geom2

        def touch(ma, mb):
            return jnp.any(active & ((ma[g1] & mb[g2]) | (ma[g2] & mb[g1])))

        fingers = [touch(self.finger_masks[k], self.object_mask) for k in range(3)]
        return jnp.stack(
            [
                touch(self.hand_mask, self.clutter_mask),
                *fingers,
                touch(self.palm_mask, self.object_mask),
                touch(self.hand_mask, self.support_mask),
            ]
        )

    def observe(self, state):
        d, ids = state.data, self.ids
        a = ids.object_qpos
        return controller.observation(
            d.qpos[jnp.asarray(ids.hand_qpos)],
            d.qpos[jnp.asarray(ids.flex_qpos)],
            d.qvel[jnp.asarray(ids.flex_dof)],
            d.qpos[a : a + 7],
            d.site_xpos[jnp.asarray(ids.tip_sites)],
            self._flags(d),
        )


def _mask(ngeom: int, geoms: Sequence[int]) -> np.ndarray:
    m = np.zeros(ngeom, bool)
    m[list(geoms)] = True
    return m


def controller_config(scene: grasp_scene.GraspScene, **overrides: Any) -> controller.ControllerConfig:
    """The :class:`~mpjax.grasping.controller.ControllerConfig` of a scene's hand (its actuators,
    finger frames, flex range, distal bend); ``overrides`` replace other fields."""
    ids, m = scene.ids, scene.mj_model
    face = -grasp_scene.PALM_HALF[2]
    k, side = grasp_scene.KNUCKLE_RADIUS, grasp_scene.SPREAD_PIVOT[1]  # fingers 1, 2 at y_h = ±side
    actuators = controller.Actuators(
        nu=int(m.nu),
        base=tuple(ids.hand_actuators),
        flex=tuple(ids.flex_actuators),
        spread=int(ids.spread_actuator),
        base_low=tuple(float(lo) for lo, _ in grasp_scene.BASE_CTRL),
        base_high=tuple(float(hi) for _, hi in grasp_scene.BASE_CTRL),
        finger_origins=((-k, side, face), (-k, -side, face), (k, 0.0, face)),
        finger_out=((-1.0, 0.0, 0.0), (-1.0, 0.0, 0.0), (1.0, 0.0, 0.0)),
    )
    finger = reactive.FingerGeometry(
        proximal=grasp_scene.PROX_LENGTH,
        distal=grasp_scene.DIST_LENGTH,
        bend=grasp_scene.DIST_BEND,
        coupling=grasp_scene.DIST_RATIO,
        max_flex=grasp_scene.FLEX_RANGE[1],
    )
    return controller.ControllerConfig(actuators=actuators, finger=finger, **overrides)


def make_task(scene: grasp_scene.GraspScene, config: controller.ControllerConfig, dtype: str = "float32") -> GraspTask:
    """The :class:`GraspTask` of a scene, its control step and horizon from the controller's."""
    frame_skip = round(config.dt / grasp_scene.TIMESTEP)
    if abs(frame_skip * grasp_scene.TIMESTEP - config.dt) > 1e-9:
        raise ValueError(f"config.dt={config.dt!r}: allowed is a multiple of the scene's {grasp_scene.TIMESTEP} s step")
    ids, ng = scene.ids, int(scene.mj_model.ngeom)
    fingers = [ids.finger_geoms[2 * i : 2 * i + 2] for i in range(3)]
    cfg = sim.MjxConfig(
        name=f"grasp-{scene.object}",
        horizon=config.horizon,
        frame_skip=frame_skip,
        dtype=dtype,
        timestep=grasp_scene.TIMESTEP,
    )
    low, high = sim._ctrl_bounds(scene.mj_model)
    jd = jnp.dtype(dtype)
    return GraspTask(
        config=cfg,
        model=sim.put_model(scene.mj_model),
        action_low=jnp.asarray(low, jd),
        action_high=jnp.asarray(high, jd),
        ids=ids,
        clutter_mask=jnp.asarray(_mask(ng, ids.clutter_geoms)),
        finger_masks=jnp.asarray(np.stack([_mask(ng, f) for f in fingers])),
        object_mask=jnp.asarray(_mask(ng, ids.object_geoms)),
        palm_mask=jnp.asarray(_mask(ng, ids.palm_geoms)),
        support_mask=jnp.asarray(_mask(ng, (ids.table_geom, *ids.riser_geoms))),
        hand_mask=jnp.asarray(_mask(ng, ids.hand_geoms)),
        placement_pos=jnp.asarray(PLACEMENT_POS, jd),
        placement_yaw=jnp.asarray(PLACEMENT_YAW, jd),
    )


# ---------------------------------------------------------------------------------------------
# Demonstration


def _minimum_jerk(u: np.ndarray) -> np.ndarray:
    u = np.clip(u, 0.0, 1.0)
    return u**3 * (10 - 15 * u + 6 * u**2)


def synthetic_demonstration(dt: float = DEMO_DT, tau: float = DEMO_TAU) -> np.ndarray:
    """(T, 6) the synthetic human-like grasp (module docstring): reach in the task frame, then
    the three flexes; T = τ/dt + 1 samples."""
    u = np.linspace(0.0, 1.0, round(tau / dt) + 1)
    x = 0.25 * (1.0 - _minimum_jerk(u))
    y = -0.15 * (1.0 - _minimum_jerk(u / 0.65))
    z = np.zeros_like(u)
    flex = np.where(
        u < 0.6,
        START_FLEX + (0.05 - START_FLEX) * _minimum_jerk(u / 0.6),
        0.05 + (0.8 - 0.05) * _minimum_jerk((u - 0.6) / 0.4),
    )
    return np.stack([x, y, z, flex, flex, flex], axis=1)


def load_demonstration(path: Path = DEMO_PATH) -> np.ndarray:
    """(T, 6) the committed demonstration (``scripts/make_grasp_demo.py`` writes it)."""
    if not Path(path).exists():
        raise ValueError(f"path={str(path)!r}: no demonstration there (run scripts/make_grasp_demo.py)")
    return np.loadtxt(path, delimiter=",", skiprows=1)


def demonstration(config: controller.ControllerConfig, demo: np.ndarray | None = None) -> dmp.Params:
    """The demonstration imitated by the controller's 6-D DMP (amplitude form, ridge)."""
    demo = load_demonstration() if demo is None else demo
    return dmp.imitate(config.dmp, jnp.asarray(demo, jnp.result_type(float)), dt=DEMO_DT, tau=DEMO_TAU)


def default_params(config: controller.ControllerConfig, demo: np.ndarray | None = None) -> controller.ControllerParams:
    """:class:`~mpjax.grasping.controller.ControllerParams` with the module's defaults."""
    dtype = jnp.result_type(float)
    return controller.ControllerParams(
        demo=demonstration(config, demo),
        reach_strength=reactive.fit_strength(config.dmp, reactive.REACH_PROFILE),
        finger_strength=reactive.fit_strength(config.dmp, reactive.FINGER_PROFILE),
        detractor=reactive.default_detractor_params(
            finger_scale=FINGER_DETRACTOR_SCALE, reach_scale=REACH_DETRACTOR_SCALE, dtype=dtype
        ),
        edgels=edges.default_params(),
        pose_pos_std=jnp.asarray(edges.POSE_POS_STD, dtype),
        pose_rot_std=jnp.asarray(edges.POSE_ROT_STD, dtype),
    )


ENGINES = ("mjx", "mujoco")  # the grasp attempts' physics: MJX, or MuJoCo C (tasks.grasp_mujoco)


def default_engine() -> str:
    """``MPJAX_GRASP_ENGINE`` if set, else ``"mjx"`` on an accelerator and ``"mujoco"`` on a CPU,
    where MuJoCo C runs the reproductions' small batches 20–50× faster (BENCHMARKS.md, ``grasp``)."""
    engine = os.environ.get("MPJAX_GRASP_ENGINE") or ("mujoco" if jax.default_backend() == "cpu" else "mjx")
    if engine not in ENGINES:
        raise ValueError(f"MPJAX_GRASP_ENGINE={engine!r}: allowed are {', '.join(ENGINES)}")
    return engine


def noise_free(params: controller.ControllerParams, task: GraspTask) -> tuple[controller.ControllerParams, GraspTask]:
    """(params, task) without perception noise (pose estimate, edgels) and without placement
    noise: attempts whose outcome depends on no draw (tests, figures)."""
    zero = jnp.zeros((), params.pose_pos_std.dtype)
    params = dataclasses.replace(
        params,
        pose_pos_std=zero,
        pose_rot_std=zero,
        edgels=dataclasses.replace(params.edgels, pos_std=np.float32(0.0), dir_std=np.float32(0.0)),
    )
    return params, dataclasses.replace(task, placement_pos=zero, placement_yaw=zero)


# ---------------------------------------------------------------------------------------------
# Designed grasps (object frame)


def _rot(yaw: float = 0.0, pitch: float = 0.0, roll: float = 0.0) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll), the base hinges' chain (intrinsic z-y-x)."""
    return Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix()


DESIGNED_GRASPS: dict[str, tuple[tuple[tuple[float, float, float], np.ndarray], ...]] = {
    # palm down over the box, fingers closing along its 10 cm length and across its 7 cm width;
    # the palm 13 cm over the box's centre puts the fingertips, which reach ~10 cm below the palm
    # face as they wrap, at the box's mid-height
    "box": (((0.0, 0.0, 0.13), _rot()), ((0.0, 0.0, 0.13), _rot(yaw=math.pi / 2))),
    # the can by its arched handle (fingers across it) and around its body from above
    "can": (((0.0, 0.0, 0.20), _rot(yaw=math.pi / 2)), ((0.0, 0.0, 0.15), _rot())),
    # the paddle by its handle (fingers across it) and pinching its rim opposite the handle
    "paddle": (((0.12, 0.0, 0.11), _rot(yaw=math.pi / 2)), ((-0.05, 0.0, 0.10), _rot())),
}


def designed_grasp(object: str, index: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(position (3,), rotation (3, 3)) of a designed grasp in the object frame."""
    grasp_scene._check_object(object)
    grasps = DESIGNED_GRASPS[object]
    if not isinstance(index, int) or not 0 <= index < len(grasps):
        raise ValueError(f"index={index!r}: allowed is 0..{len(grasps) - 1} for {object!r}")
    p, r = grasps[index]
    return np.asarray(p, np.float64), r


def perturbed_grasps(
    seed: int, object: str, n: int, pos_std: float = 0.01, rot_std: float = math.radians(10.0)
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """n grasps drawn around the designed ones (spec §8.1 item 6: 1–3 cm, 10–20°; the defaults are
    its lower end, module docstring): a designed grasp uniformly, its position + N(0, pos_std² I₃),
    its orientation turned by exp([ω]×), ω ~ N(0, rot_std² I₃) (about the hand's own axes).

    Returns:
      (positions (n, 3), rotations (n, 3, 3), which designed grasp (n,)), NumPy, object frame.
    """
    grasp_scene._check_object(object)
    if not isinstance(n, int) or n < 1:
        raise ValueError(f"n={n!r}: allowed is an integer ≥ 1")
    rng = np.random.default_rng(seed)
    designed = DESIGNED_GRASPS[object]
    which = rng.integers(0, len(designed), n)
    pos = np.stack([np.asarray(designed[k][0]) for k in which]) + rng.normal(0.0, pos_std, (n, 3))
    turn = Rotation.from_rotvec(rng.normal(0.0, rot_std, (n, 3))).as_matrix()
    rot = np.einsum("nij,njk->nik", np.stack([designed[k][1] for k in which]), turn)
    return pos, rot, which


# ---------------------------------------------------------------------------------------------
# Running attempts


def attempts(
    scene_edgels: edges.SceneEdgels, positions: Any, rotations: Any, reactive_on: Any = 1.0
) -> controller.Attempt:
    """A batch of B :class:`~mpjax.grasping.controller.Attempt` from positions (B, 3), rotations
    (B, 3, 3) and ``reactive_on`` ((B,) or scalar), in one scene (its edgels broadcast) or in one
    scene each (``scene_edgels`` from :func:`scene_batch`)."""
    pos = jnp.asarray(positions, jnp.result_type(float))
    rot = jnp.asarray(rotations, pos.dtype)
    if pos.ndim != 2 or pos.shape[1] != 3 or rot.shape != (pos.shape[0], 3, 3):
        raise ValueError(f"positions {pos.shape}, rotations {rot.shape}: allowed are (B, 3) and (B, 3, 3)")
    b = pos.shape[0]
    flag = jnp.broadcast_to(jnp.asarray(reactive_on, pos.dtype), (b,))
    batched = np.ndim(scene_edgels.owner) == 2  # from scene_batch: one scene per attempt already
    if batched and np.shape(scene_edgels.owner)[0] != b:
        raise ValueError(f"scene_edgels holds {np.shape(scene_edgels.owner)[0]} scenes for {b} attempts")
    scene = scene_edgels
    if not batched:
        scene = jax.tree.map(lambda x: np.broadcast_to(np.asarray(x), (b, *np.shape(x))), scene_edgels)
    return controller.Attempt(position=pos, rotation=rot, reactive=flag, scene=scene)


def scene_batch(
    scenes: Sequence[grasp_scene.GraspScene], config: controller.ControllerConfig, which: Any, dtype: str = "float32"
) -> tuple[GraspTask, Any, edges.SceneEdgels]:
    """Attempts in several scenes of one object (clutter layouts) in one compiled call.

    Args:
      scenes: S scenes of one object and one clutter structure (e.g. several seeds).
      which: (B,) ints, each attempt's scene.

    Returns:
      (task, task_axes, scene_edgels): the task with the model fields that differ between the
      scenes carried per attempt (B, …) and ``task_axes`` saying so (pass both to :func:`run`),
      and the attempts' :class:`~mpjax.grasping.edges.SceneEdgels` (B, …) for :func:`attempts`'
      ``scene_edgels``.

    Raises:
      ValueError: no scenes, scenes of different objects or structures, ``which`` out of range.
    """
    if not scenes:
        raise ValueError("scenes=[]: allowed is a non-empty sequence of GraspScenes")
    idx = np.asarray(which)
    ok = idx.ndim == 1 and idx.size > 0 and np.issubdtype(idx.dtype, np.integer)
    if not ok or idx.min() < 0 or idx.max() >= len(scenes):
        raise ValueError(f"which={which!r}: allowed is a non-empty (B,) array of ints in 0..{len(scenes) - 1}")
    objects = {sc.object for sc in scenes}
    if len(objects) != 1 or len({sc.ids.clutter_geoms for sc in scenes}) != 1:
        raise ValueError(f"scenes hold objects {sorted(objects)}: allowed are scenes of one object and one structure")
    tasks = [make_task(sc, config, dtype) for sc in scenes]
    models = [t.model for t in tasks]
    leaves = [jax.tree.leaves(m) for m in models]
    treedef = jax.tree.structure(models[0])
    if any(len(lv) != len(leaves[0]) for lv in leaves):
        raise ValueError("scenes have models of different structures: allowed are scenes of one object and structure")
    per, axes = [], []
    for column in zip(*leaves, strict=True):
        first = np.asarray(column[0])
        if all(np.shape(c) == first.shape and np.array_equal(np.asarray(c), first) for c in column[1:]):
            per.append(column[0])
            axes.append(None)
        else:
            per.append(jnp.asarray(np.stack([np.asarray(c) for c in column])[idx]))
            axes.append(0)
    task = dataclasses.replace(tasks[0], model=jax.tree.unflatten(treedef, per))
    task_axes = dataclasses.replace(jax.tree.map(lambda _: None, tasks[0]), model=jax.tree.unflatten(treedef, axes))
    stacked = edges.stack_scenes(scenes)
    scene_edgels = jax.tree.map(lambda x: np.asarray(x)[idx], stacked)
    return task, task_axes, scene_edgels


def run(
    keys: jax.Array,
    task: GraspTask,
    policy: controller.ReactiveGrasp,
    params: controller.ControllerParams,
    batch: controller.Attempt,
    *,
    record: str = "summary",
    task_axes: Any = None,
    params_batched: bool = False,
) -> tuple[controller.GraspOutcome, Any]:
    """Run B attempts in one compiled call (:func:`mpjax.rollout.rollout_batch`, the controller
    as a stateful policy). ``keys`` (B,): an attempt's placement and perception noise; the same
    key with ``reactive = 0`` is its counterfactual; ``params_batched``: ``params`` carries a
    leading (B,) axis (one set of constants per attempt, e.g. a sweep of the detractor gains).
    Returns (outcome, trajectory)."""
    traj = engine.rollout_batch(
        keys, task, policy, (params, batch), params_batched=(params_batched, True), record=record, task_axes=task_axes
    )
    return controller.outcome(policy.config, traj.policy_state, ~traj.nonfinite), traj


__all__ = [
    "DEMO_PATH",
    "DESIGNED_GRASPS",
    "ENGINES",
    "GraspTask",
    "attempts",
    "controller_config",
    "default_engine",
    "default_params",
    "demonstration",
    "designed_grasp",
    "load_demonstration",
    "make_task",
    "noise_free",
    "perturbed_grasps",
    "run",
    "scene_batch",
    "synthetic_demonstration",
]
