r"""The reactive DMP grasp controller as a stateful policy of the rollout engine (Kroemer et al. 2010,
Sec. 3 and 4.2; spec ``grasping_cgb_reactive.md`` §3.6, "one grasp trial, end to end").

One attempt, for a grasp pose (p, R) proposed in the object frame (the learner's action through
:func:`mpjax.grasping.pose.action_to_pose`):

1. **Perceive** (``init``): the object's pose is estimated with noise (:func:`edges.perturb_pose`,
   5 mm and 2.5° per axis), the scene's edgels are observed with the object's at the *estimated*
   pose (:func:`edges.observe`), and the goal hand pose is the grasp composed with the estimate,
   g = x̂ + R̂ p, R_g = R̂ R (the robot knows only its estimate; the true placement noise of ±1 cm
   and ±5° yaw is the task's, :mod:`tasks.grasp_task`).
2. **Preshape** (``init``): each finger's flex goal from the local contact line of the object's
   edgels in its frame at the goal pose (:func:`reactive.preshape_flex`), backed off by
   ``clearance``; the demonstrated goal where no line is found.
3. **Reach and preshape** (stage 0, τ + ``settle`` seconds): one 6-D amplitude-form DMP — three
   reach axes in the task frame R = [x_p y_p z_p] (:func:`reactive.task_frame`; x_p = −a, a the
   goal's approach direction −R_g e_z) and the three finger flexes — with the robust amplitude
   (η = 0.25), trained on one demonstration (:mod:`tasks.grasp_task` generates and commits it),
   plus the detractors as coupling accelerations: the reach field on Y_p, Z_p, gated by the
   reach strength s_h(x) (strongest in the first 70 %), and the finger field, an opening flex
   acceleration gated by s_f(x) (strongest in the last 30 %). The orientation turns on the
   geodesic from the start to R_g (slerp) with a minimum-jerk time profile that ends at
   ``orient_end`` τ (spec §3.4a [P]).
4. **Close** (stage 1): every finger's flex command grows at ``close_rate`` (equal rate) until the
   finger stalls — its command leads its measured flex by ``stall_lag`` (the position servo is
   then pressing with about kp·lag; the Barrett's breakaway) — or reaches the flex limit, or
   ``close_max`` passes. A stalled finger presses, its command ``press`` ahead of its flex
   (finger 3 with twice the torque of fingers 1 and 2, which it opposes); once all have stalled
   the grasp settles for ``squeeze_time``. θ⁰ is the measured flex at the end, and the commands
   freeze there (the Barrett's motors stop and their worm gears hold).
5. **Lift** (stage 2): the hand rises by ``lift_height`` along world z over ``lift_time``
   (minimum jerk), holds ``hold_time``; then θ¹, the object's height and the finger–object
   contacts are read (stage 3, done).

**Reward** (spec §8.3 item 15 [P]): r = 0 unless the object rose ≥ ``min_rise`` above its start
and ≥ 2 fingers touch it; otherwise r = exp(−Σ_f |θ¹_f − θ⁰_f| / θ_s), θ_s = 0.15 rad.
**Metrics**: a hand–clutter contact during stage 0 (the paper's 8.3 % analogue), a finger–object
contact during stage 0 (the paper's "fingers always opened sufficiently": target none), a
hand–support contact (the paddle's riser, the table) during stage 0, which preshape lines were
used. The counterfactual (spec §8.4 item 20, its first variant) is the same attempt with
``Attempt.reactive = 0``: no detractors and the demonstrated, unpreshaped finger goals, from the
same start to the same goal, with the same episode key (hence the same placement and the same
perception): its stage-0 clutter contact is the 85.4 % analogue.

**Infeasible grasps** (spec §8.1.5): a goal hand position outside the base actuators' range, or a
goal orientation whose pitch (R = Rz(yaw) Ry(pitch) Rx(roll), the base hinges) lies within
``pitch_margin`` of ±π/2 (the chain's singularity), is not executed: the hand holds its start
pose and the outcome says ``feasible = False``, reward 0.

**Choices where the texts are silent** (beyond :mod:`mpjax.grasping.reactive`'s):

* the detractors act on the *measured* hand: the reach field on four hand points, the palm
  centre and the three fingertips (the paper's end effector is one point; a hand's fingertips
  reach 12 cm past its palm, and clutter meets them first), their task-frame pushes summed; the
  finger field on each measured fingertip. The preshape and the finger field's *opening* part
  see the object's edgels only (the paper's scene representation knows which ECVDs are the
  object's projected model); the reach field sees every edgel (object, clutter, support); the
  scene's edgels (clutter, support) drive the fingers *closed* near them, gated by s_h + s_f
  (the paper's optional "similar potential can drive the hand closed near ECVDs belonging to
  the scene", §3.5), so that open fingers fold past the clutter.
* τ = 2 s (the spec's [P] is 3 s; a DMP is time-scalable, and the issue's budget is an attempt of
  ≈ 4 s simulated), ``settle`` 0.2 s after τ before closing.
* the spread is fixed at 0 (two fingers opposite one, spec §8.2 item 12).
* ``clearance`` 0.1 rad: the preshape puts the fingertip on the contact line, which at the end of
  the approach would be a contact; the paper's preshape "places the fingers close enough to the
  object for a controlled grasp", so the goal stops short of it.

Observation (:data:`OBS_SIZE` = 34, :func:`observation` builds it; the task :mod:`tasks.grasp_task`
provides it): hand base qpos (6: x, y, z, yaw, pitch, roll), flex (3), flex velocity (3), the
object's free-joint qpos (7), fingertip positions (3 × 3, world), contact flags (6: hand–clutter,
finger 1/2/3–object, palm–object, hand–support). Action: the scene's ``nu`` actuator commands
(:class:`Actuators` says where the base, the flexes and the spread go).

References: O. Kroemer, R. Detry, J. Piater, J. Peters, "Combining active learning and reactive
control for robot grasping", Robotics and Autonomous Systems 58 (2010) 1105–1116.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
from jax.scipy.spatial.transform import Rotation

from mpjax._checks import check_float, check_interval
from mpjax._struct import config_dataclass, pytree_dataclass
from mpjax.grasping import edges, reactive
from mpjax.grasping.pose import _exp_so3, _log_so3
from mpjax.primitives import dmp

__all__ = [
    "FLAGS",
    "OBS_SIZE",
    "Actuators",
    "Attempt",
    "ControllerConfig",
    "ControllerParams",
    "ControllerState",
    "GraspOutcome",
    "ReactiveGrasp",
    "euler_to_matrix",
    "matrix_to_euler",
    "observation",
    "outcome",
]

# -- the observation's layout ----------------------------------------------------------------
HAND, FLEX, FLEX_VEL, OBJECT, TIPS, FLAG = (0, 6), (6, 9), (9, 12), (12, 19), (19, 28), (28, 34)
OBS_SIZE = 34
FLAGS = ("hand_clutter", "finger1_object", "finger2_object", "finger3_object", "palm_object", "hand_support")
REACH, CLOSE, LIFT, DONE = 0, 1, 2, 3  # ControllerState.stage


def observation(hand_qpos, flex, flex_vel, object_qpos, tips, flags) -> jax.Array:
    """(34,) the controller's observation from its parts ((6,), (3,), (3,), (7,), (3, 3), (6,) bool)."""
    return jnp.concatenate(
        [hand_qpos, flex, flex_vel, object_qpos, jnp.reshape(tips, (9,)), jnp.asarray(flags, hand_qpos.dtype)]
    )


def _part(obs: jax.Array, span: tuple[int, int]) -> jax.Array:
    return obs[span[0] : span[1]]


# -- rotations ---------------------------------------------------------------------------------


def euler_to_matrix(euler: jax.Array) -> jax.Array:
    """R = Rz(yaw) Ry(pitch) Rx(roll) (3, 3) from (yaw, pitch, roll): the base hinges' chain."""
    y, p, r = euler[0], euler[1], euler[2]
    cy, sy, cp, sp, cr, sr = jnp.cos(y), jnp.sin(y), jnp.cos(p), jnp.sin(p), jnp.cos(r), jnp.sin(r)
    return jnp.stack(
        [
            jnp.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr]),
            jnp.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr]),
            jnp.stack([-sp, cp * sr, cp * cr]),
        ]
    )


def matrix_to_euler(rot: jax.Array, near: jax.Array | None = None) -> jax.Array:
    """(yaw, pitch, roll) of R = Rz Ry Rx, pitch ∈ [−π/2, π/2]; with ``near`` (3,), yaw and roll
    are moved by multiples of 2π to the values closest to it (the hinges are unbounded, so a
    command must not jump by 2π where atan2 wraps)."""
    pitch = jnp.arcsin(jnp.clip(-rot[2, 0], -1.0, 1.0))
    yaw = jnp.arctan2(rot[1, 0], rot[0, 0])
    roll = jnp.arctan2(rot[2, 1], rot[2, 2])
    out = jnp.stack([yaw, pitch, roll])
    if near is None:
        return out
    wrapped = near + jnp.remainder(out - near + math.pi, 2 * math.pi) - math.pi
    return out.at[0].set(wrapped[0]).at[2].set(wrapped[2])


def _minimum_jerk(u: jax.Array) -> jax.Array:
    u = jnp.clip(u, 0.0, 1.0)
    return u**3 * (10.0 - 15.0 * u + 6.0 * u**2)


# -- configuration ---------------------------------------------------------------------------


@config_dataclass
class Actuators:
    """Where the controller's commands go in the scene's control vector (static).

    Attributes:
      nu: the scene's actuator count.
      base: (6,) the base actuators (x, y, z, yaw, pitch, roll); ``base_low``/``base_high`` their
        control ranges (the feasibility box of a goal).
      flex: (3,) the flex actuators of fingers 1, 2, 3; ``spread`` the spread actuator.
      finger_origins, finger_out: (3,) each: a finger's flex-axis origin in the hand frame and its
        outward unit direction at flex 0 (the reactive finger frame's y_f; x_f = −z_h).
    """

    nu: int
    base: tuple[int, ...]
    flex: tuple[int, ...]
    spread: int
    base_low: tuple[float, ...]
    base_high: tuple[float, ...]
    finger_origins: tuple[tuple[float, float, float], ...]
    finger_out: tuple[tuple[float, float, float], ...]


@config_dataclass
class ControllerConfig:
    """Static constants of the controller (module docstring; times in seconds, angles radians).

    Attributes:
      actuators: :class:`Actuators` of the scene.
      dt: control period (the task's control step).
      tau: the reach's duration τ; ``settle`` extra DMP time before closing.
      eta: η of the robust amplitude (§3.4b; 0.25).
      orient_end: fraction of τ at which the orientation reaches the goal.
      clearance: how far each preshape flex stops short of its contact line.
      spread: the fixed spread angle.
      close_rate, close_max, stall_lag, squeeze_time: closing at equal rate (rad/s), its longest
        duration (s), the command lead that counts as a stall (rad), how long the grasp settles
        once every finger has stalled (s).
      press: (3,) how far a stalled finger's command leads its flex while it squeezes (rad; the
        servo's kp = 5 N·m/rad makes 0.15 → 0.75 N·m and 0.3 → 1.5 N·m, its limit).
      lift_height, lift_time, hold_time: the lift (m, s, s).
      min_rise, reward_scale: the reward's rise threshold (m) and θ_s (rad).
      pitch_margin: a goal pitch within this of ±π/2 is infeasible.
      preshape, finger: :class:`reactive.PreshapeConfig`, :class:`reactive.FingerGeometry`.
      n_basis: K of the DMP (and of the strength profiles); α's from ``tasks.dmp_presets.GRASP``'s
        values (25, 6.25, 4.6).
    """

    actuators: Actuators
    dt: float = 0.01
    tau: float = 2.0
    settle: float = 0.2
    eta: float = 0.25
    orient_end: float = 0.7
    clearance: float = 0.1
    spread: float = 0.0
    close_rate: float = 1.0
    close_max: float = 1.5
    stall_lag: float = 0.15
    squeeze_time: float = 0.3
    press: tuple[float, float, float] = (0.15, 0.15, 0.3)
    lift_height: float = 0.10
    lift_time: float = 1.0
    hold_time: float = 0.5
    min_rise: float = 0.05
    reward_scale: float = 0.15
    pitch_margin: float = 0.05
    preshape: reactive.PreshapeConfig = reactive.PreshapeConfig()
    finger: reactive.FingerGeometry = reactive.FingerGeometry(bend=math.radians(42.0))
    n_basis: int = 25
    alpha_z: float = 25.0
    beta_z: float = 6.25
    alpha_x: float = 4.6

    def __post_init__(self) -> None:
        for name in ("dt", "tau", "close_rate", "close_max", "stall_lag", "lift_time", "min_rise", "reward_scale"):
            check_float(f"ControllerConfig.{name}", getattr(self, name), 0.0)
        for name in ("settle", "squeeze_time", "hold_time", "clearance", "lift_height", "pitch_margin"):
            check_float(f"ControllerConfig.{name}", getattr(self, name), 0.0, low_open=False)
        check_interval("ControllerConfig.eta", self.eta, 0.0, 1.0, low_open=False)
        check_interval("ControllerConfig.orient_end", self.orient_end, 0.0, 1.0)

    @property
    def dmp(self) -> dmp.Config:
        """The 6-D amplitude-form DMP (3 reach axes, 3 flexes) stepped every ``dt``."""
        return dmp.Config(
            n_dims=6,
            n_basis=self.n_basis,
            formulation="amplitude",
            alpha_z=self.alpha_z,
            beta_z=self.beta_z,
            alpha_x=self.alpha_x,
            dt=self.dt,
            n_steps=max(1, round(self.tau / self.dt)),
        )

    @property
    def duration(self) -> float:
        """The longest attempt: reach + settle + close + lift + hold (s)."""
        return self.tau + self.settle + self.close_max + self.lift_time + self.hold_time

    @property
    def horizon(self) -> int:
        """Control steps that cover :attr:`duration` (plus 2 for the stage switches)."""
        return math.ceil(self.duration / self.dt) + 2


@pytree_dataclass
class ControllerParams:
    """Traced constants shared by the attempts of a batch.

    Attributes:
      demo: the demonstration's :class:`dmp.Params` (6 dims; its y0, goal are y0_T, g_T of the
        robust amplitude).
      reach_strength, finger_strength: (K,) weights of s_h(x), s_f(x) (:func:`reactive.fit_strength`).
      detractor: :class:`reactive.DetractorParams`.
      edgels: :class:`edges.EdgelParams` (camera, noise).
      pose_pos_std, pose_rot_std: () the pose estimate's noise (m, rad).
    """

    demo: dmp.Params
    reach_strength: jax.Array
    finger_strength: jax.Array
    detractor: reactive.DetractorParams
    edgels: edges.EdgelParams
    pose_pos_std: jax.Array
    pose_rot_std: jax.Array


@pytree_dataclass
class Attempt:
    """One grasp attempt's inputs.

    Attributes:
      position: (3,) the grasp's hand (palm centre) position in the object frame.
      rotation: (3, 3) the grasp's hand orientation in the object frame.
      reactive: () 1.0 for the reactive controller, 0.0 for the counterfactual (no detractors, the
        demonstrated finger goals).
      scene: the scene's :class:`edges.SceneEdgels` (one scene; the batch may hold several of one
        structure).
    """

    position: jax.Array
    rotation: jax.Array
    reactive: jax.Array
    scene: edges.SceneEdgels


@pytree_dataclass
class ControllerState:
    """The controller's state through one attempt (module docstring)."""

    stage: jax.Array
    stage_time: jax.Array
    motion: dmp.State
    motion_params: dmp.Params
    frame: jax.Array
    start_rot: jax.Array
    goal_rot: jax.Array
    goal_pos: jax.Array
    euler: jax.Array
    base_cmd: jax.Array
    flex_cmd: jax.Array
    stalled: jax.Array
    squeeze: jax.Array
    edgels: edges.Edgels
    estimate: jax.Array
    preshape: jax.Array
    used_line: jax.Array
    feasible: jax.Array
    object_z0: jax.Array
    theta0: jax.Array
    theta1: jax.Array
    rise: jax.Array
    touching: jax.Array
    clutter_contact: jax.Array
    object_contact: jax.Array
    support_contact: jax.Array
    clutter_steps: jax.Array


@pytree_dataclass
class GraspOutcome:
    """An attempt's result (batched: a leading axis).

    Attributes:
      reward: () in [0, 1] (module docstring); 0 for an infeasible, unfinished or non-finite one.
      success: () bool, the object was lifted (rise ≥ ``min_rise``, ≥ 2 fingers on it).
      rise: () m, the object's height at the end over its start.
      finger_motion: () rad, Σ_f |θ¹_f − θ⁰_f|.
      fingers_on_object: () int, fingers touching the object at the end.
      clutter_contact, object_contact, support_contact: () bool, a hand contact with the clutter,
        a finger contact with the object, a hand contact with the table or riser, during the reach.
      clutter_steps: () int, control steps of the reach with a hand–clutter contact.
      used_line: (3,) bool, which fingers' preshape came from a contact line.
      preshape: (3,) the flex goals.
      feasible, finished: () bool.
    """

    reward: jax.Array
    success: jax.Array
    rise: jax.Array
    finger_motion: jax.Array
    fingers_on_object: jax.Array
    clutter_contact: jax.Array
    object_contact: jax.Array
    support_contact: jax.Array
    clutter_steps: jax.Array
    used_line: jax.Array
    preshape: jax.Array
    feasible: jax.Array
    finished: jax.Array


# -- the policy --------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class ReactiveGrasp:
    """The reactive grasp controller (module docstring): a stateful policy of
    :mod:`mpjax.rollout` with params ``(ControllerParams, Attempt)``. Frozen and hashable (a static
    argument of the compiled rollout)."""

    config: ControllerConfig

    # -- perception, goals, preshape ------------------------------------------------------
    def _finger_frames(self, pos: jax.Array, rot: jax.Array) -> tuple[jax.Array, jax.Array]:
        """World origins (3, 3) and frames (3, 3, 3) (columns x_f, y_f, z_f) of the fingers at a
        hand pose."""
        a = self.config.actuators
        origins = pos[None, :] + jnp.asarray(a.finger_origins, pos.dtype) @ rot.T
        out = jnp.asarray(a.finger_out, pos.dtype) @ rot.T  # y_f
        down = jnp.broadcast_to(-rot[:, 2], out.shape)  # x_f = −z_h
        frames = jnp.stack([down, out, jnp.cross(down, out)], axis=2)
        return origins, frames

    def preshape(self, params: ControllerParams, edgels: edges.Edgels, pos, rot, reactive_on) -> tuple[jax.Array, ...]:
        """(flex goals (3,), used_line (3,) bool) at the goal hand pose (module docstring, step 2)."""
        cfg = self.config
        demo_goal = params.demo.goal[3:]
        origins, frames = self._finger_frames(pos, rot)
        mask = edgels.valid & (edgels.source == edges.OBJECT)

        def one(origin, frame, demo):
            v = reactive.to_frame(origin, frame, edgels.positions)
            e = reactive.directions_to_frame(frame, edgels.directions)
            return reactive.preshape_flex(cfg.preshape, cfg.finger, v, e, mask, demo)

        flex, used = jax.vmap(one)(origins, frames, demo_goal)
        used = used & (reactive_on > 0.5)
        flex = jnp.where(used, jnp.maximum(flex - cfg.clearance, 0.0), demo_goal)
        return flex, used

    def feasible(self, pos: jax.Array, rot: jax.Array) -> jax.Array:
        """() bool: the goal lies in the base's control box, away from the pitch singularity."""
        a = self.config.actuators
        euler = matrix_to_euler(rot)
        low, high = jnp.asarray(a.base_low, pos.dtype), jnp.asarray(a.base_high, pos.dtype)
        in_box = jnp.all((pos >= low[:3]) & (pos <= high[:3]))
        return in_box & (jnp.abs(euler[1]) <= math.pi / 2 - self.config.pitch_margin)

    def init(self, key, params: tuple[ControllerParams, Attempt], obs: jax.Array) -> ControllerState:
        cp, at = params
        cfg = self.config
        dtype = obs.dtype
        k_pose, k_edge = jax.random.split(key)
        true_pose = _part(obs, OBJECT)
        estimate = edges.perturb_pose(k_pose, true_pose, cp.pose_pos_std, cp.pose_rot_std)
        seen = edges.observe(k_edge, at.scene, estimate, cp.edgels)
        obj_rot = Rotation.from_quat(jnp.roll(estimate[3:], -1)).as_matrix()  # MuJoCo's w first; normalised
        goal_pos = estimate[:3] + obj_rot @ at.position
        goal_rot = obj_rot @ at.rotation
        feasible = self.feasible(goal_pos, goal_rot)
        hand = _part(obs, HAND)
        start_pos, start_euler = hand[:3], hand[3:]
        start_rot = euler_to_matrix(start_euler)
        frame = reactive.task_frame(start_pos, goal_pos, -goal_rot[:, 2])
        flex_goal, used = self.preshape(cp, seen, goal_pos, goal_rot, at.reactive)
        flex0 = _part(obs, FLEX)
        y0 = jnp.concatenate([frame.T @ start_pos, flex0])
        goal = jnp.concatenate([frame.T @ goal_pos, flex_goal])
        amp = reactive.robust_amplitude(goal, y0, cp.demo.goal, cp.demo.y0, cfg.eta)
        motion_params = dataclasses.replace(
            cp.demo, y0=y0, goal=goal, amplitude=amp, yd0=jnp.zeros_like(y0), tau=jnp.asarray(cfg.tau, dtype)
        )
        z3 = jnp.zeros((3,), dtype)
        f = jnp.zeros((), bool)
        return ControllerState(
            stage=jnp.where(feasible, REACH, DONE).astype(jnp.int32),
            stage_time=jnp.zeros((), dtype),
            motion=dmp.initial_state(cfg.dmp, motion_params),
            motion_params=motion_params,
            frame=frame,
            start_rot=start_rot,
            goal_rot=goal_rot,
            goal_pos=goal_pos,
            euler=start_euler,
            base_cmd=hand,
            flex_cmd=flex0,
            stalled=jnp.zeros((3,), bool),
            squeeze=jnp.zeros((), dtype),
            edgels=seen,
            estimate=estimate,
            preshape=flex_goal,
            used_line=used,
            feasible=feasible,
            object_z0=true_pose[2],
            theta0=z3,
            theta1=z3,
            rise=jnp.zeros((), dtype),
            touching=jnp.zeros((4,), bool),
            clutter_contact=f,
            object_contact=f,
            support_contact=f,
            clutter_steps=jnp.zeros((), jnp.int32),
        )

    # -- the stages -----------------------------------------------------------------------
    def _reach(self, cp: ControllerParams, at: Attempt, st: ControllerState, obs: jax.Array) -> ControllerState:
        cfg = self.config
        x = dmp.phase(cfg.dmp, cfg.tau, st.motion.t)
        e = st.edgels
        palm = _part(obs, HAND)[:3]
        tips = _part(obs, TIPS).reshape(3, 3)
        points = jnp.concatenate([palm[None, :], tips])

        def reach(q):
            return reactive.reach_detractor(q, e.positions, e.directions, e.valid, cp.detractor, st.frame)

        push = jax.vmap(reach)(points).sum(axis=0)
        obj = e.valid & (e.source == edges.OBJECT)
        scene = e.valid & (e.source != edges.OBJECT)

        def finger_field(mask, det):
            return jax.vmap(lambda p: reactive.finger_detractor(p, e.positions, e.directions, mask, det))(tips)

        closing = dataclasses.replace(
            cp.detractor, finger_scale=cp.detractor.scene_finger_scale, finger_length=cp.detractor.scene_finger_length
        )

        s_h = reactive.strength(cfg.dmp, cp.reach_strength, x)
        s_f = reactive.strength(cfg.dmp, cp.finger_strength, x)
        # the object's edges open the fingers (late, s_f); the scene's (clutter, support) close them
        # while the hand passes (s_h + s_f: the whole approach, and still 0 at the end)
        flex_acc = (s_h + s_f) * finger_field(scene, closing) - s_f * finger_field(obj, cp.detractor)
        coupling = at.reactive * jnp.concatenate([s_h * push, flex_acc])
        motion = dmp.step(cfg.dmp, st.motion_params, st.motion, coupling)
        u = _minimum_jerk(motion.t / (cfg.orient_end * cfg.tau))
        rot = st.start_rot @ _exp_so3(u * _log_so3(st.start_rot.T @ st.goal_rot))
        euler = matrix_to_euler(rot, near=st.euler)
        base = jnp.concatenate([st.frame @ motion.y[:3], euler])
        flex = jnp.clip(motion.y[3:], 0.0, cfg.finger.max_flex)
        done = motion.t >= cfg.tau + cfg.settle - 0.5 * cfg.dt
        return dataclasses.replace(
            st,
            motion=motion,
            euler=euler,
            base_cmd=base,
            flex_cmd=flex,
            stage=jnp.where(done, CLOSE, REACH).astype(jnp.int32),
            stage_time=jnp.where(done, 0.0, st.stage_time + cfg.dt),
        )

    def _close(self, st: ControllerState, obs: jax.Array) -> ControllerState:
        cfg = self.config
        flex = _part(obs, FLEX)
        stalled = st.stalled | (st.flex_cmd - flex > cfg.stall_lag)
        # a stalled finger presses: its command leads its flex by `press` (finger 3 twice as far
        # as fingers 1 and 2, so that the one finger balances the two opposite it and the
        # object does not slide towards it); frozen from the lift on (the Barrett's breakaway:
        # the motor stops and its worm gear holds)
        press = jnp.asarray(cfg.press, flex.dtype)
        cmd = jnp.where(stalled, flex + press, st.flex_cmd + cfg.close_rate * cfg.dt)
        cmd = jnp.minimum(cmd, cfg.finger.max_flex)
        at_limit = cmd >= cfg.finger.max_flex - 1e-6
        t = st.stage_time + cfg.dt
        closed = jnp.all(stalled | at_limit)
        # the squeeze: once every finger has stalled, the grasp settles for squeeze_time
        settled = jnp.where(closed, st.squeeze + cfg.dt, 0.0)
        done = (settled >= cfg.squeeze_time - 0.5 * cfg.dt) | (t >= cfg.close_max - 0.5 * cfg.dt)
        return dataclasses.replace(
            st,
            flex_cmd=cmd,
            stalled=stalled,
            squeeze=settled,
            theta0=flex,
            stage=jnp.where(done, LIFT, CLOSE).astype(jnp.int32),
            stage_time=jnp.where(done, 0.0, t),
        )

    def _lift(self, st: ControllerState, obs: jax.Array) -> ControllerState:
        cfg = self.config
        flex = _part(obs, FLEX)
        t = st.stage_time + cfg.dt
        dz = cfg.lift_height * _minimum_jerk(t / cfg.lift_time) - cfg.lift_height * _minimum_jerk(
            st.stage_time / cfg.lift_time
        )
        base = st.base_cmd.at[2].add(dz)
        done = t >= cfg.lift_time + cfg.hold_time - 0.5 * cfg.dt
        flags = _part(obs, FLAG) > 0.5
        return dataclasses.replace(
            st,
            base_cmd=base,
            theta1=flex,
            rise=_part(obs, OBJECT)[2] - st.object_z0,
            touching=flags[1:5],
            stage=jnp.where(done, DONE, LIFT).astype(jnp.int32),
            stage_time=t,
        )

    def act(self, params, st: ControllerState, obs: jax.Array, t, key):
        cp, at = params
        cfg = self.config
        flags = _part(obs, FLAG) > 0.5
        reaching = st.stage == REACH
        st = dataclasses.replace(
            st,
            clutter_contact=st.clutter_contact | (reaching & flags[0]),
            object_contact=st.object_contact | (reaching & jnp.any(flags[1:4])),
            support_contact=st.support_contact | (reaching & flags[5]),
            clutter_steps=st.clutter_steps + (reaching & flags[0]).astype(jnp.int32),
        )
        st = jax.lax.switch(
            jnp.clip(st.stage, 0, 3),
            [
                lambda s: self._reach(cp, at, s, obs),
                lambda s: self._close(s, obs),
                lambda s: self._lift(s, obs),
                lambda s: s,
            ],
            st,
        )
        a = cfg.actuators
        ctrl = jnp.zeros((a.nu,), obs.dtype)
        ctrl = ctrl.at[jnp.asarray(a.base)].set(st.base_cmd)
        ctrl = ctrl.at[jnp.asarray(a.flex)].set(st.flex_cmd)
        ctrl = ctrl.at[a.spread].set(cfg.spread)
        return ctrl, st, {}


def outcome(config: ControllerConfig, state: ControllerState, finite: jax.Array | None = None) -> GraspOutcome:
    """The :class:`GraspOutcome` of final controller states (any leading batch shape); ``finite``
    (same batch shape, bool) marks attempts whose rollout stayed finite (``~traj.nonfinite``):
    the others score 0."""
    finished = (state.stage == DONE) & state.feasible
    if finite is not None:
        finished = finished & finite
    on_object = jnp.sum(state.touching[..., :3], axis=-1)
    motion = jnp.sum(jnp.abs(state.theta1 - state.theta0), axis=-1)
    success = finished & (state.rise >= config.min_rise) & (on_object >= 2)
    reward = jnp.where(success, jnp.exp(-motion / config.reward_scale), 0.0)
    return GraspOutcome(
        reward=reward,
        success=success,
        rise=state.rise,
        finger_motion=motion,
        fingers_on_object=on_object,
        clutter_contact=state.clutter_contact,
        object_contact=state.object_contact,
        support_contact=state.support_contact,
        clutter_steps=state.clutter_steps,
        used_line=state.used_line,
        preshape=state.preshape,
        feasible=state.feasible,
        finished=finished,
    )
