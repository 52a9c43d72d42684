r"""Humanoid balance episodes on the HOAP-2 stand-in (:mod:`tasks.hoap2`): the MJX task, the same
episodes in MuJoCo C, the experiments' disturbances, and the synergies of the robot.

Thesis Ch. 6 §6.4; spec ``thesis_part2_dmp_synergies.md`` §2.5–2.9, §5 items 12–17.

**Task** (:class:`BalanceTask`): physics 2 ms, control 8 ms (4 physics steps per action). The
action is the 25 joint targets (clipped to the servos' ranges); the task adds the platform's
two hinge targets Θ(t) and the wind force on the torso W(t) from its schedules (one row per
control step). A reset places the robot in ``q_start`` with the feet flat on the platform and
the SP centre (``origin``, in the left sole's frame) over the platform's pivot, at rest, the
soles 0.5 mm into the platform (so both feet are in contact at the first observation).

**Observation** (:func:`observation`, (6,), a function of ``sensordata`` only, so MuJoCo C and
MJX give the same): the mCoP (2,) — the force-weighted mean of the eight sole sensors' points
in the platform's frame (x forward, y = the thesis' z lateral; 0 where no sensor is loaded) —,
the total sole force over the robot's weight, the pelvis' height above the platform, its tilt
from the vertical (rad; the pelvis, not the torso, so that a waist bend is not a fall), and the
**SP margin**: the mCoP's distance to the border of the
support polygon of the loaded sensors (their bounding box in the platform frame; negative
outside, −1 with no load).

**Falls**: an episode ends (terminated, counted) when the pelvis tilts more than ``fall_tilt``
(0.5 rad) from the vertical or the soles carry less than 5 % of the weight for a control step
(the thesis: "the mCoP left the SP and the robot fell").

**MuJoCo C** (:class:`MujocoBalance`): the same model, reset and observation; ``mujoco.rollout``
advances a batch of episodes by one control step on all host threads and the controller (the
same JAX stateful policy, jitted and vmapped) computes the next targets on the host. The
physics differs from MJX by the engines' numerics only (tests compare them).

**Disturbances** (spec §5 item 15): :func:`surfboard` — independent random step sequences per
axis (amplitudes U(−a, a), durations U(d₀, d₁)) through the third-order low-pass
((1 − p)/(1 − p z⁻¹))³, p = 0.997 (the thesis' "FIR filter with three poles at 0.997"),
sampled at the 8 ms control step (a 2.7 s time constant per stage; at the 2 ms physics step
it would be 0.67 s). :func:`winds` — W₁ = [0, 0, 5] N on [5, 10] s and W₂ = [5, 0, −5] N on
[15, 20] s in the thesis' Webots frame (right-handed, y up, x forward, so its z points to the
robot's right): ours (x, y, z) = (W_x, −W_z, W_y), i.e. W₁ pushes the torso 5 N to the right
(−y), W₂ 5 N forwards and 5 N to the left. The text calls both "from the right", which the
numbers cannot both be (spec §5 item 9); we follow the numbers and the frame. In the same frame
the thesis' s_z > 0 moves the CoM to the right: our s_z (positive to the left, +y) is minus the
thesis' (Fig. 6.5 C, "[0/−0.8], bending to the left", is our s_z = +0.8).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.spatial.transform import Rotation

from mpjax import sim
from mpjax._struct import pytree_dataclass, static_field
from mpjax.primitives import synergies as ks
from tasks import hoap2

OBS_DIM = 6
FALL_TILT = 0.5
LOW_LOAD = 0.05
SINK = 5e-4  # m: the soles start this far in the platform, so both feet carry load from t = 0


# ---------------------------------------------------------------------------------------------
# Observation


def observation(sensordata: jax.Array, weight: float) -> jax.Array:
    """(6,) [mCoP_x, mCoP_y, load, pelvis height, pelvis tilt, SP margin] (module docstring) from one
    ``sensordata`` (38,) row of :mod:`tasks.hoap2`'s model; ``weight`` the robot's weight (N)."""
    force = jnp.maximum(sensordata[:8], 0.0)
    points = sensordata[8:32].reshape(8, 3)[:, :2]
    total = jnp.sum(force)
    loaded = force > 0.01 * weight
    cop = jnp.where(total > 0, force @ points / jnp.maximum(total, 1e-9), 0.0)
    big = 1e3
    lo = jnp.min(jnp.where(loaded[:, None], points, big), axis=0)
    hi = jnp.max(jnp.where(loaded[:, None], points, -big), axis=0)
    margin = jnp.where(jnp.any(loaded), jnp.min(jnp.concatenate([cop - lo, hi - cop])), -1.0)
    height = sensordata[34]
    tilt = jnp.arccos(jnp.clip(sensordata[37], -1.0, 1.0))
    return jnp.stack([cop[0], cop[1], total / weight, height, tilt, margin])


def fallen(obs: jax.Array, fall_tilt: float = FALL_TILT) -> jax.Array:
    """() bool: the pelvis tilted past ``fall_tilt`` or the soles lost their load."""
    return (obs[4] > fall_tilt) | (obs[2] < LOW_LOAD)


# ---------------------------------------------------------------------------------------------
# Placement


def _quat_wxyz(rot: jax.Array) -> jax.Array:
    xyzw = Rotation.from_matrix(rot).as_quat()
    return jnp.concatenate([xyzw[3:], xyzw[:3]])


def stance_qpos(model: Any, robot: ks.RobotIndex, layout: hoap2.Layout, q: jax.Array, origin: jax.Array) -> jax.Array:
    """(nq,) qpos with the robot in posture ``q`` (25,), its left sole flat on the level platform
    and the SP centre ``origin`` (3,) (left sole frame) over the platform's pivot."""
    f = ks.frames(model, robot, q)
    r_root = f["left_rot"].T  # the left sole level with the world
    sole = -origin - jnp.asarray([0.0, 0.0, SINK], q.dtype)  # the sole's world position (its frame is the world's)
    p_root = sole - r_root @ f["left_pos"]
    qpos = jnp.zeros((model.nq,), q.dtype)
    qpos = qpos.at[np.asarray(layout.qpos)].set(q)
    root = layout.root_qpos
    qpos = qpos.at[root : root + 3].set(p_root).at[root + 3 : root + 7].set(_quat_wxyz(r_root).astype(q.dtype))
    return qpos


# ---------------------------------------------------------------------------------------------
# The MJX task


@pytree_dataclass
class BalanceTask(sim.MjxTask):
    """The robot on its platform under a disturbance schedule (module docstring).

    Fields beyond :class:`mpjax.sim.MjxTask`'s: ``q_start`` (25,), ``origin`` (3,), ``platform``
    (T, 2) Θ targets (rad), ``wind`` (T, 3) N, ``weight`` () N; ``layout``, ``robot`` static.
    Any of them may be batched with ``task_axes`` (e.g. one schedule per episode)."""

    q_start: jax.Array = None
    origin: jax.Array = None
    platform: jax.Array = None
    wind: jax.Array = None
    weight: jax.Array = None
    layout: hoap2.Layout = static_field(default=None)
    robot: ks.RobotIndex = static_field(default=None)
    fall_tilt: float = static_field(default=FALL_TILT)

    @property
    def action_dim(self) -> int:
        return len(hoap2.JOINTS)

    @property
    def obs_dim(self) -> int:
        return OBS_DIM

    def reset(self, key):
        """The robot at rest in ``q_start``, its servos already commanding it (so that the first
        observation's contact forces are those of standing, not of servos pulling to 0)."""
        qpos, qvel, context = self.initial(key)
        ctrl = (
            jnp.zeros((self.model.nu,), self.dtype)
            .at[np.asarray(self.layout.actuators)]
            .set(jnp.clip(self.q_start.astype(self.dtype), self.action_low, self.action_high))
        )
        act = ctrl[np.asarray(self.layout.actuators)]  # the servos' command filters (one act per robot servo)
        data = sim.make_data(self.model).replace(qpos=qpos, qvel=qvel, ctrl=ctrl, act=act)
        data = sim.forward(self.model, data)
        return sim.MjxState(data=data, context=context, t=jnp.zeros((), jnp.int32))

    def initial(self, key):
        qpos = stance_qpos(self.model, self.robot, self.layout, self.q_start.astype(self.dtype), self.origin)
        return qpos, jnp.zeros((self.model.nv,), self.dtype), jnp.zeros((0,), self.dtype)

    def step(self, key, state, action):
        self.check_action(action)
        u = jnp.clip(action.astype(self.dtype), self.action_low, self.action_high)
        t = jnp.clip(state.t, 0, self.platform.shape[0] - 1)
        ctrl = jnp.zeros((self.model.nu,), self.dtype)
        ctrl = ctrl.at[np.asarray(self.layout.actuators)].set(u)
        ctrl = ctrl.at[np.asarray(self.layout.platform_actuators)].set(self.platform[t].astype(self.dtype))
        xfrc = (
            jnp.zeros((self.model.nbody, 6), self.dtype).at[self.layout.torso, :3].set(self.wind[t].astype(self.dtype))
        )
        data = state.data.replace(ctrl=ctrl, xfrc_applied=xfrc)
        data = jax.lax.fori_loop(0, self.config.frame_skip, lambda _, d: sim.step(self.model, d), data)
        next_state = sim.MjxState(data=data, context=state.context, t=state.t + 1)
        obs = self.observe(next_state)
        return next_state, jnp.zeros((), self.dtype), fallen(obs, self.fall_tilt)

    def observe(self, state):
        return observation(state.data.sensordata, self.weight).astype(self.dtype)


def weight_of(mj_model: Any) -> float:
    """The robot's weight (N)."""
    lay = hoap2.layout(mj_model)
    return float(np.sum(np.asarray(mj_model.body_mass)[list(lay.robot_bodies)]) * -mj_model.opt.gravity[2])


def make_task(
    mj_model: Any,
    q_start: np.ndarray,
    origin: np.ndarray,
    platform: np.ndarray,
    wind: np.ndarray,
    *,
    dtype: str = "float32",
    fall_tilt: float = FALL_TILT,
) -> BalanceTask:
    """The :class:`BalanceTask` of ``mj_model`` (:func:`tasks.hoap2.load`) over ``len(platform)``
    control steps.

    Raises:
      ValueError: schedules of other shapes than (T, 2) and (T, 3) with the same T ≥ 1, or a
        ``q_start`` that is not (25,).
    """
    platform, wind = np.asarray(platform, np.float64), np.asarray(wind, np.float64)
    if platform.ndim != 2 or platform.shape[1] != 2 or platform.shape[0] < 1:
        raise ValueError(f"platform has shape {platform.shape}; allowed is (T, 2) with T ≥ 1")
    if wind.shape != (platform.shape[0], 3):
        raise ValueError(f"wind has shape {wind.shape}; allowed is (T, 3) = {(platform.shape[0], 3)}")
    if np.shape(q_start) != (len(hoap2.JOINTS),):
        raise ValueError(f"q_start has shape {np.shape(q_start)}; allowed is ({len(hoap2.JOINTS)},)")
    lay = hoap2.layout(mj_model)
    jd = jnp.float64 if dtype == "float64" else jnp.float32
    low, high = (np.asarray(mj_model.actuator_ctrlrange)[list(lay.actuators), i] for i in (0, 1))
    config = sim.MjxConfig(
        name="hoap2-balance",
        horizon=int(platform.shape[0]),
        frame_skip=hoap2.CONTROL_SKIP,
        observe=("sensordata",),
        dtype=dtype,
        timestep=float(mj_model.opt.timestep),
    )
    config.validate()
    return BalanceTask(
        config=config,
        model=sim.put_model(mj_model),
        action_low=jnp.asarray(low, jd),
        action_high=jnp.asarray(high, jd),
        q_start=jnp.asarray(q_start, jd),
        origin=jnp.asarray(origin, jd),
        platform=jnp.asarray(platform, jd),
        wind=jnp.asarray(wind, jd),
        weight=jnp.asarray(weight_of(mj_model), jd),
        layout=lay,
        robot=hoap2.robot_index(mj_model),
        fall_tilt=fall_tilt,
    )


# ---------------------------------------------------------------------------------------------
# MuJoCo C


class MujocoBalance:
    """Balance episodes of ``mujoco.rollout`` (MuJoCo C) with a JAX stateful policy on the host.

    Args:
      mj_models: one ``MjModel`` or one per episode (link-scaled variants).
      nthread: rollout threads (default: all host CPUs).
    """

    def __init__(self, mj_models: Any, nthread: int | None = None, fall_tilt: float = FALL_TILT):
        import os

        import mujoco
        from mujoco import rollout as mj_rollout

        self.models = list(mj_models) if isinstance(mj_models, list | tuple) else [mj_models]
        self.nthread = nthread or os.cpu_count() or 1
        self._rollout = mj_rollout.Rollout(nthread=self.nthread)
        self.datas = [mujoco.MjData(self.models[0]) for _ in range(self.nthread)]
        self.layout = hoap2.layout(self.models[0])
        self.spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        self.control_spec = mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_XFRC_APPLIED
        self.nstate = mujoco.mj_stateSize(self.models[0], self.spec)
        self.fall_tilt = fall_tilt

    def close(self) -> None:
        self._rollout.close()

    def _models(self, b: int) -> list:
        if len(self.models) == 1:
            return self.models * b
        if len(self.models) != b:
            raise ValueError(f"{len(self.models)} models for a batch of {b} episodes; allowed is 1 or {b}")
        return self.models

    def run(
        self,
        keys: jax.Array,
        policy: Any,
        params: Any,
        q_start: np.ndarray,
        origin: np.ndarray,
        platform: np.ndarray,
        wind: np.ndarray,
        params_batched: Any = False,
    ) -> dict[str, np.ndarray]:
        """B episodes (``keys`` (B,)) of ``policy`` over T = len(platform) control steps.

        ``q_start`` (25,) or (B, 25), ``origin`` (3,) or (B, 3), ``platform`` (T, 2) or (B, T, 2),
        ``wind`` (T, 3) or (B, T, 3); ``params_batched`` a bool or a pytree prefix of bools (as
        :func:`mpjax.rollout.rollout_batch`'s). Returns ``observations`` (B, T, 6) (before each step),
        ``extras`` (dict of (B, T, ...)), ``length`` (B,) control steps until the fall or T,
        ``fell`` (B,) bool, ``finite`` (B,) bool."""
        import mujoco

        b = int(keys.shape[0])
        models = self._models(b)
        platform = np.broadcast_to(np.asarray(platform, np.float64), (b, *np.shape(platform)[-2:]))
        wind = np.broadcast_to(np.asarray(wind, np.float64), (b, *np.shape(wind)[-2:]))
        q_start = np.broadcast_to(np.asarray(q_start, np.float64), (b, len(hoap2.JOINTS)))
        origin = np.broadcast_to(np.asarray(origin, np.float64), (b, 3))
        horizon = platform.shape[1]
        state = np.empty((b, self.nstate))
        sens = np.empty((b, models[0].nsensordata))
        d = self.datas[0]
        placed: dict[int, tuple] = {}  # per distinct model: its MJX model, robot index, layout (not per episode)
        for i in range(b):
            m = models[i]
            if id(m) not in placed:
                placed[id(m)] = (sim.put_model(m), hoap2.robot_index(m), hoap2.layout(m), weight_of(m))
            mx, robot, lay_m, _ = placed[id(m)]
            mujoco.mj_resetData(m, d)
            q = jnp.asarray(q_start[i], jnp.float32)
            d.qpos[:] = np.asarray(_STANCE(mx, robot, lay_m, q, jnp.asarray(origin[i], q.dtype)))
            low, high = (np.asarray(m.actuator_ctrlrange)[list(self.layout.actuators), j] for j in (0, 1))
            d.ctrl[list(self.layout.actuators)] = np.clip(q_start[i], low, high)  # as BalanceTask.reset
            d.act[:] = d.ctrl[list(self.layout.actuators)]
            mujoco.mj_forward(m, d)
            mujoco.mj_getState(m, d, state[i], self.spec)
            sens[i] = d.sensordata
        weights = np.asarray([placed[id(m)][3] for m in models])
        obs = np.asarray(_observe_batch(jnp.asarray(sens, jnp.float32), jnp.asarray(weights, jnp.float32)))
        init, act = _policy_fns(policy, params_batched)
        keys_run = jax.vmap(lambda k: jax.random.split(k)[1])(keys)
        pstate = init(keys_run, params, jnp.asarray(obs))
        k = hoap2.CONTROL_SKIP
        nbody = models[0].nbody
        lay = self.layout
        ctrl = np.zeros((b, k, models[0].nu + 6 * nbody))
        out_state = np.empty((b, k, self.nstate))
        out_sens = np.empty((b, k, models[0].nsensordata))
        observations = np.zeros((b, horizon, 6))
        extras: dict[str, list] = {}
        low, high = (np.asarray(models[0].actuator_ctrlrange)[list(lay.actuators), j] for j in (0, 1))
        alive = np.ones(b, bool)
        length = np.full(b, horizon, np.int64)
        for t in range(horizon):
            observations[:, t] = obs
            u, pstate, ext = act(params, pstate, jnp.asarray(obs, jnp.float32), jnp.asarray(t, jnp.int32), keys_run)
            for name, value in ext.items():
                extras.setdefault(name, []).append(np.asarray(value))
            c = np.zeros((b, models[0].nu))
            c[:, list(lay.actuators)] = np.clip(np.asarray(u, np.float64), low, high)
            c[:, list(lay.platform_actuators)] = platform[:, t]
            xfrc = np.zeros((b, nbody, 6))
            xfrc[:, lay.torso, :3] = wind[:, t]
            ctrl[:] = np.concatenate([c, xfrc.reshape(b, -1)], axis=1)[:, None, :]
            self._rollout.rollout(
                models,
                self.datas,
                state,
                ctrl,
                control_spec=self.control_spec,
                nstep=k,
                state=out_state,
                sensordata=out_sens,
                skip_checks=True,
            )
            state = np.where(alive[:, None], out_state[:, -1], state)
            obs_new = np.asarray(
                _observe_batch(jnp.asarray(out_sens[:, -1], jnp.float32), jnp.asarray(weights, jnp.float32))
            )
            fell = alive & (
                (obs_new[:, 4] > self.fall_tilt) | (obs_new[:, 2] < LOW_LOAD) | ~np.isfinite(obs_new).all(1)
            )
            length[fell] = t + 1
            alive &= ~fell
            obs = np.where(alive[:, None], obs_new, obs)
            if not alive.any():
                observations[:, t + 1 :] = obs[:, None]
                break
        finite = np.isfinite(state).all(axis=1)
        ext_arr = {n: np.stack(v, axis=1) for n, v in extras.items()}
        return {
            "observations": observations,
            "extras": ext_arr,
            "length": length,
            "fell": length < horizon,
            "finite": finite,
        }


# stance_qpos for every model of the same sizes in one program (link-scaled variants are arguments)
_STANCE = jax.jit(stance_qpos, static_argnums=(1, 2))


@jax.jit
def _observe_batch(sens: jax.Array, weights: jax.Array) -> jax.Array:
    return jax.vmap(observation)(sens, weights)


@functools.cache
def _policy_fns(policy: Any, params_batched: Any):
    axis = jax.tree.map(lambda b: 0 if b else None, params_batched)
    init = jax.jit(jax.vmap(policy.init, in_axes=(0, axis, 0)))
    act = jax.jit(jax.vmap(policy.act, in_axes=(axis, 0, 0, None, 0)))
    return init, act


# ---------------------------------------------------------------------------------------------
# Disturbances


def surfboard(
    key: jax.Array,
    horizon: int,
    *,
    amplitude: float = math.radians(6.0),
    durations: tuple[float, float] = (1.0, 4.0),
    pole: float = 0.997,
    dt: float = hoap2.TIMESTEP * hoap2.CONTROL_SKIP,
) -> np.ndarray:
    """(T, 2) platform angles (Θ_x, Θ_y) (rad): random steps through the 3-pole low-pass
    (module docstring). Amplitude and duration ranges are our choice (the thesis gives none)."""
    t = np.arange(horizon) * dt
    out = np.zeros((horizon, 2))
    for axis, k in enumerate(jax.random.split(key, 2)):
        k_amp, k_dur = jax.random.split(k)
        n = int(horizon * dt / durations[0]) + 2
        dur = np.asarray(jax.random.uniform(k_dur, (n,), minval=durations[0], maxval=durations[1]))
        amp = np.asarray(jax.random.uniform(k_amp, (n,), minval=-amplitude, maxval=amplitude))
        edges = np.cumsum(dur)
        steps = amp[np.searchsorted(edges, t, side="right")]
        y = steps
        for _ in range(3):  # ((1 − p)/(1 − p z⁻¹))³
            z = np.zeros_like(y)
            acc = 0.0
            for i, v in enumerate(y):
                acc = pole * acc + (1 - pole) * v
                z[i] = acc
            y = z
        out[:, axis] = y
    return out


def winds(horizon: int, dt: float = hoap2.TIMESTEP * hoap2.CONTROL_SKIP) -> np.ndarray:
    """(T, 3) the torso force (N) of E1: W₁ on [5, 10) s and W₂ on [15, 20) s (module docstring)."""
    t = np.arange(horizon) * dt
    out = np.zeros((horizon, 3))
    w1 = np.array([0.0, -5.0, 0.0])  # thesis [0, 0, 5]: Webots z is the robot's right, our −y
    w2 = np.array([5.0, 5.0, 0.0])  # thesis [5, 0, −5]
    out[(t >= 5) & (t < 10)] = w1
    out[(t >= 15) & (t < 20)] = w2
    return out


def still(horizon: int) -> tuple[np.ndarray, np.ndarray]:
    """A level platform and no wind over ``horizon`` control steps."""
    return np.zeros((horizon, 2)), np.zeros((horizon, 3))


__all__ = [
    "BalanceTask",
    "MujocoBalance",
    "fallen",
    "make_task",
    "observation",
    "stance_qpos",
    "still",
    "surfboard",
    "winds",
]


# ---------------------------------------------------------------------------------------------
# The robot's synergies


LIFT = {"rleg_joint_3": -0.75, "rleg_joint_4": 1.5, "rleg_joint_5": -0.55}  # the right foot ≈ 4 cm up


@dataclasses.dataclass(frozen=True)
class Robot:
    """Everything the Ch. 6 experiments share (:func:`setup`).

    Attributes:
      mj_model: the ``MjModel`` (:func:`tasks.hoap2.load`); ``model`` its ``mjx.Model``.
      config: the :class:`~mpjax.primitives.synergies.SynergyConfig` (both supports share it);
        ``support`` / ``support_single`` the two :class:`~mpjax.primitives.synergies.Support`.
      synergies: Φ_x, Φ_z of double support (from q_init), ``q_init`` (25,) and their
        ``origin`` (3,) (the SP centre in the left sole's frame).
      q_single: the single-support posture (CoM over the left sole's centre, right foot lifted);
        ``s_single`` (2,) its DS-KS parameters (the thesis' s_z = 0.195 counterpart).
      synergies_single: SS-KS (the left leg only, from q_single).
      build_seconds: wall time of the two table builds (compile included).
    """

    mj_model: Any
    model: Any
    config: ks.SynergyConfig
    support: ks.Support
    support_single: ks.Support
    synergies: ks.Synergies
    q_single: np.ndarray
    s_single: np.ndarray
    synergies_single: ks.Synergies
    build_seconds: float

    @property
    def q_init(self) -> np.ndarray:
        return np.asarray(self.synergies.q_init)

    @property
    def origin(self) -> np.ndarray:
        return np.asarray(self.synergies.origin)

    @property
    def leg_mask(self) -> np.ndarray:
        mask = np.zeros(len(hoap2.JOINTS))
        mask[list(hoap2.layout(self.mj_model).legs)] = 1.0
        return mask

    @property
    def left_mask(self) -> np.ndarray:
        mask = np.zeros(len(hoap2.JOINTS))
        mask[list(hoap2.joint_index(hoap2.LEFT_LEG))] = 1.0
        return mask


def _lifted(q: jax.Array) -> jax.Array:
    return q.at[np.asarray(hoap2.joint_index(tuple(LIFT)))].set(jnp.asarray(list(LIFT.values()), q.dtype))


def single_support_parameters(
    model: Any, config: ks.SynergyConfig, syn: ks.Synergies, iterations: int = 8
) -> jax.Array:
    """(2,) the DS-KS parameters s₀ at which the posture with the right leg lifted (:data:`LIFT`)
    has its pCoM over the left sole's centre: Newton steps on s ↦ pCoM(lifted(posture(s)))."""
    left = frames_left_centre(model, config.robot, syn)

    def residual(s):
        return ks.pcom(model, config.robot, _lifted(ks.posture(syn, s[0], s[1], clip=True)), syn.origin) - left

    def newton(_, s):
        return s - jnp.linalg.solve(jax.jacfwd(residual)(s), residual(s))

    return jax.lax.fori_loop(0, iterations, newton, jnp.zeros((2,), syn.q_init.dtype))


def frames_left_centre(model: Any, robot: ks.RobotIndex, syn: ks.Synergies) -> jax.Array:
    """(2,) the left sole's centre in the double-support SP frame."""
    return -syn.origin[:2]


_POSTURE = jax.jit(ks.balance_posture, static_argnums=1)
BUILD = jax.jit(ks.build, static_argnums=1)  # one jitted build, shared by its callers (and the tests)


def setup(load: float = 1e-6, dtype: Any = jnp.float32) -> Robot:
    """Build the robot and its synergies: q_init from :func:`tasks.hoap2.nominal_posture`
    (pCoM at the SP centre), Φ_x/Φ_z of double support, the single-support posture and SS-KS."""
    import time

    mj_model = hoap2.load(load)
    model = sim.put_model(mj_model)
    config = hoap2.synergy_config(mj_model)
    double, single = hoap2.synergy_support(config, "double"), hoap2.synergy_support(config, "left")
    start = time.perf_counter()
    q_init, _ = _POSTURE(model, config, double, jnp.asarray(hoap2.nominal_posture(), dtype))
    syn = jax.block_until_ready(BUILD(model, config, double, q_init))
    s0 = jax.jit(single_support_parameters, static_argnums=1)(model, config, syn)
    q_single = _lifted(ks.posture(syn, s0[0], s0[1], clip=True))
    syn_single = jax.block_until_ready(BUILD(model, config, single, q_single))
    return Robot(
        mj_model=mj_model,
        model=model,
        config=config,
        support=double,
        support_single=single,
        synergies=syn,
        q_single=np.asarray(q_single),
        s_single=np.asarray(s0),
        synergies_single=syn_single,
        build_seconds=time.perf_counter() - start,
    )


# ---------------------------------------------------------------------------------------------
# Batches of episodes on either engine

ENGINES = ("mujoco", "mjx")


def default_engine() -> str:
    """``MPJAX_BALANCE_ENGINE`` if set, else MuJoCo C on a CPU and MJX on an accelerator (MuJoCo
    C's threads are faster than MJX on a CPU for the batch sizes of the Ch. 6 experiments)."""
    import os

    engine = os.environ.get("MPJAX_BALANCE_ENGINE") or ("mujoco" if jax.default_backend() == "cpu" else "mjx")
    if engine not in ENGINES:
        raise ValueError(f"MPJAX_BALANCE_ENGINE={engine!r}: allowed are {', '.join(ENGINES)}")
    return engine


def batch_params(b: int, synergies: ks.Synergies, **fields: Any):
    """:class:`~mpjax.primitives.synergy_control.BalanceParams` with a leading (B,) axis on every
    leaf: ``fields`` (gains (2,) or (B, 2), reference (T, 2) or (B, T, 2), program (T, 25) or
    (B, T, 25), mask (25,) or (B, 25), s0, enabled, half_extent) are broadcast."""
    from mpjax.primitives import synergy_control as sc

    shapes = {
        "gains": (2,),
        "reference": None,
        "program": None,
        "mask": (25,),
        "s0": (2,),
        "enabled": (),
        "half_extent": (2,),
    }
    out = {}
    for name, tail in shapes.items():
        value = jnp.asarray(fields[name], jnp.float32)
        if tail is None:  # time-indexed: (T, d) or (B, T, d)
            tail = value.shape[-2:]
        if value.shape == tuple(tail):
            value = jnp.broadcast_to(value, (b, *tail))
        if value.shape != (b, *tail):
            raise ValueError(f"{name} has shape {value.shape}; allowed are {tuple(tail)} or {(b, *tail)}")
        out[name] = value
    syn = jax.tree.map(lambda x: jnp.broadcast_to(x, (b, *x.shape)), synergies)
    return sc.BalanceParams(synergies=syn, **out)


def run_episodes(
    engine: str,
    mj_models: Any,
    policy: Any,
    params: Any,
    q_start: np.ndarray,
    origin: np.ndarray,
    platform: np.ndarray,
    wind: np.ndarray,
    key: jax.Array | None = None,
    params_batched: Any = True,
) -> dict[str, np.ndarray]:
    """B balance episodes (``params`` batched over B, or as the prefix ``params_batched`` says) on
    ``engine`` (:data:`ENGINES`).

    ``mj_models``: one ``MjModel`` or a list of B (link-scaled variants); ``q_start`` (B, 25),
    ``origin`` (B, 3), ``platform`` (B, T, 2), ``wind`` (B, T, 3). Returns ``observations``
    (B, T, 6), ``s`` (B, T, 2), ``length`` (B,) control steps and ``fell`` (B,) bool.
    """
    if engine not in ENGINES:
        raise ValueError(f"engine={engine!r}: allowed are {', '.join(ENGINES)}")
    models = list(mj_models) if isinstance(mj_models, list | tuple) else [mj_models]
    b = int(np.shape(q_start)[0])
    keys = jax.random.split(jax.random.PRNGKey(0) if key is None else key, b)
    if engine == "mujoco":
        peer = MujocoBalance(models if len(models) > 1 else models[0])
        try:
            out = peer.run(keys, policy, params, q_start, origin, platform, wind, params_batched=params_batched)
        finally:
            peer.close()
        return {
            "observations": out["observations"],
            "s": out["extras"]["s"],
            "length": out["length"],
            "fell": out["fell"],
        }
    from mpjax import rollout as engine_

    task = make_task(models[0], np.zeros(25), np.zeros(3), np.asarray(platform)[0], np.asarray(wind)[0])
    fields = {
        "q_start": jnp.asarray(q_start, task.dtype),
        "origin": jnp.asarray(origin, task.dtype),
        "platform": jnp.asarray(platform, task.dtype),
        "wind": jnp.asarray(wind, task.dtype),
    }
    axes = dict.fromkeys(fields, 0)
    if len(models) > 1:
        stacked = {name: np.stack([getattr(m, name) for m in models]) for name in hoap2.SCALED_FIELDS}
        model, model_axes = sim.randomize(task.model, stacked)
        fields["model"], axes["model"] = model, model_axes
    task = dataclasses.replace(task, **fields)
    task_axes = dataclasses.replace(jax.tree.map(lambda _: None, task), **axes)
    traj = engine_.rollout_batch(keys, task, policy, params, params_batched=params_batched, task_axes=task_axes)
    length = np.asarray(traj.length)
    return {
        "observations": np.asarray(traj.observations),
        "s": np.asarray(traj.extras["s"]),
        "length": length,
        "fell": np.asarray(traj.terminated),
    }
