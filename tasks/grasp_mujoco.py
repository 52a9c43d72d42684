r"""Grasp attempts on MuJoCo C: the reactive grasp controller's per-step policy ported to NumPy,
run on ``mujoco.rollout`` — the peer of the ``grasp`` benchmark, and the engine of
``grasp-learning --engine mujoco`` (small sequential batches, where MuJoCo C on the host's
threads is 20–50× faster than MJX on a CPU: BENCHMARKS.md, ``grasp``).

What is ported: :meth:`mpjax.grasping.controller.ReactiveGrasp.act` — the reach stage (the 6-D
amplitude-form DMP step, exact discretisation, with the detractor couplings of
:mod:`mpjax.grasping.reactive`: the reach field on the palm and the three fingertips, the
finger fields of the object's and of the scene's edgels, both gated by the phase strengths
s_h(x), s_f(x); the SO(3) slerp with minimum-jerk timing and the hinge-wrapping Euler
conversion), the close and lift stages, the contact bookkeeping, and
:func:`mpjax.grasping.controller.outcome`. What is not: ``init`` (the pose estimate, the observed
edgels, the goal, the preshape, the DMP's start and amplitude) — perception is one-off and the
same for both sides, so :class:`MujocoPeer` calls the JAX ``init`` once per batch (vmapped, jitted)
and :meth:`NumpyGrasp.state` converts its :class:`~mpjax.grasping.controller.ControllerState` to
NumPy.

Notation and shapes (B attempts in a leading axis, no Python loop over them): E' valid edgels per
attempt (padded to the batch's largest count), K = 25 basis functions, P = 4 hand points (palm
centre, fingertips 1–3), O = 34 the observation (:mod:`mpjax.grasping.controller`'s layout), nu the
scene's actuators.

  x = exp(−α_x t / τ)                          the phase; ψ(x) x / Σψ the normalised basis (K,)
  s(x) = max(ψ(x)x/Σψ · w, 0)                  the strength profiles (w: the fitted weights)
  [y_{n+1}; z_{n+1}] = A [y_n; z_n] + Γ u_n    the DMP's exact zero-order-hold step,
  u_n = α_zβ_z g + a ⊙ (W ψx/Σψ)(x(t + Δt/2)) + τ² c   with the coupling c (6,) held over it
  rot = R_s exp(m(t/(0.7τ)) ω),  ω = log(R_sᵀ R_g)   the orientation (m: minimum jerk)

**Choices** (none changes a number beyond rounding; the tests compare against the JAX ``act``):

* precision: float64 (MuJoCo C's), except the detractor fields, float32 by default (the JAX
  controller's precision; 1.8x faster than float64 on the reach fields, measured on 2 cores);
* invalid edgels are dropped when the state is converted (they enter no blend: their relevance
  weight is 0), so the fields run over E' ≤ E rows (≈ 410 of 544 for the cluttered box);
* ω = log(R_sᵀ R_g) is constant over an attempt and computed once in :meth:`NumpyGrasp.state`;
* each stage is computed for the attempts in it (boolean index), not for all attempts with a
  select as ``vmap(lax.switch)`` does;
* the reach fields run in blocks of :data:`BLOCK` attempts, coordinates first ((3, block, P, E')
  planes), so that their temporaries stay in cache, and the blocks run on a thread pool of
  ``nthread`` threads (NumPy's loops release the GIL);
* the relevance weights and the perpendiculars of a fingertip are shared by its reach push and
  its two finger fields (the JAX code evaluates them per field); the finger field's
  ρ eᶻ/(1 + eᶻ)² is evaluated as ρ e⁻ᶻ/(1 + e⁻ᶻ)² (the same function, no overflow in float32).

**Physics** (:class:`MujocoPeer`): the same MJCF with sensors added — framepos of the three
fingertip sites and contact sensors (``data="found"``) for the six flags — which change nothing in
the dynamics. Per control step the commands of all attempts (clipped to the actuators' ranges,
as the rollout engine does) go to one ``Rollout.rollout`` call with ``nstep = frame_skip`` over
all host threads; the observation is read from its last state (qpos, qvel) and sensordata. The
sensors are evaluated in the forward pass of ``mj_step``, before the integration, like the
``site_xpos`` and the contacts MJX leaves in its ``mjx.Data`` after a step: the observation means
the same on both sides. One difference: ``mujoco.rollout`` takes a ``FULLPHYSICS`` state, which has
no solver warm start, and returns none, so every control step's first physics step starts the
Newton solver cold (MJX carries ``qacc_warmstart`` through the attempt); the solver converges to
its tolerance either way, in 2 % more iterations over an attempt (measured: 3043 against 2980
with the warm start carried, same final state to 3e-9 m).
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import math
import os
from typing import Any

import jax
import numpy as np
import scipy.linalg

from mpjax.grasping import controller as C
from mpjax.grasping import edges

BLOCK = 32  # attempts per block of the reach fields (module docstring; 16–64 ran alike, 256 1.6x slower)
EXP_CLIP = 80.0  # the finger field's sigmoid argument is clipped here, as in reactive.finger_detractor

__all__ = ["BLOCK", "MujocoPeer", "NumpyGrasp", "NumpyState", "peer_model"]


# -- SO(3) and Euler helpers, batched over a leading axis -------------------------------------


def _hat(w: np.ndarray) -> np.ndarray:
    z = np.zeros(w.shape[:-1])
    return np.stack(
        [
            np.stack([z, -w[..., 2], w[..., 1]], -1),
            np.stack([w[..., 2], z, -w[..., 0]], -1),
            np.stack([-w[..., 1], w[..., 0], z], -1),
        ],
        -2,
    )


def exp_so3(w: np.ndarray) -> np.ndarray:
    """exp([ω]×) (..., 3, 3) of ω (..., 3) (Rodrigues, with the series near 0 as in ``pose._exp_so3``)."""
    theta2 = np.sum(w * w, axis=-1)
    small = theta2 < 1e-8
    t2 = np.where(small, 1.0, theta2)
    t = np.sqrt(t2)
    a = np.where(small, 1.0 - theta2 / 6.0, np.sin(t) / t)[..., None, None]
    b = np.where(small, 0.5 - theta2 / 24.0, (1.0 - np.cos(t)) / t2)[..., None, None]
    k = _hat(w)
    return np.eye(3) + a * k + b * (k @ k)


def log_so3(r: np.ndarray) -> np.ndarray:
    """ω (..., 3), ‖ω‖ ≤ π, of R (..., 3, 3): from the canonical quaternion (Shepperd's pivot)."""
    r00, r11, r22 = r[..., 0, 0], r[..., 1, 1], r[..., 2, 2]
    tr = r00 + r11 + r22
    d0, d1, d2 = r[..., 2, 1] - r[..., 1, 2], r[..., 0, 2] - r[..., 2, 0], r[..., 1, 0] - r[..., 0, 1]
    s01, s02, s12 = r[..., 0, 1] + r[..., 1, 0], r[..., 0, 2] + r[..., 2, 0], r[..., 1, 2] + r[..., 2, 1]
    cands = np.stack(
        [
            np.stack([1.0 + tr, d0, d1, d2], -1),
            np.stack([d0, 1.0 + r00 - r11 - r22, s01, s02], -1),
            np.stack([d1, s01, 1.0 - r00 + r11 - r22, s12], -1),
            np.stack([d2, s02, s12, 1.0 - r00 - r11 + r22], -1),
        ],
        -2,
    )
    pivot = np.argmax(np.stack([tr, r00, r11, r22], -1), axis=-1)
    q = np.take_along_axis(cands, pivot[..., None, None], axis=-2)[..., 0, :]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    q = np.where(q[..., :1] < 0, -q, q)
    w, v = q[..., 0], q[..., 1:]
    s = np.linalg.norm(v, axis=-1)
    small = s < 1e-6
    s_safe = np.where(small, 1.0, s)
    w_safe = np.maximum(w, 1e-30)
    factor = np.where(small, 2.0 / w_safe * (1.0 - s**2 / (3.0 * w_safe**2)), 2.0 * np.arctan2(s_safe, w) / s_safe)
    return factor[..., None] * v


def matrix_to_euler(rot: np.ndarray, near: np.ndarray) -> np.ndarray:
    """(yaw, pitch, roll) (B, 3) of R = Rz Ry Rx (B, 3, 3), yaw and roll moved by multiples of 2π
    next to ``near`` (B, 3) (``controller.matrix_to_euler``)."""
    pitch = np.arcsin(np.clip(-rot[:, 2, 0], -1.0, 1.0))
    yaw = np.arctan2(rot[:, 1, 0], rot[:, 0, 0])
    roll = np.arctan2(rot[:, 2, 1], rot[:, 2, 2])
    out = np.stack([yaw, pitch, roll], axis=1)
    wrapped = near + np.remainder(out - near + math.pi, 2 * math.pi) - math.pi
    out[:, 0], out[:, 2] = wrapped[:, 0], wrapped[:, 2]
    return out


def _minimum_jerk(u: np.ndarray) -> np.ndarray:
    u = np.clip(u, 0.0, 1.0)
    return u**3 * (10.0 - 15.0 * u + 6.0 * u**2)


# -- the state ---------------------------------------------------------------------------------


@dataclasses.dataclass
class NumpyState:
    """The controller's state for B attempts (NumPy, a leading B axis; the JAX state's fields that
    ``act`` and ``outcome`` use, and ``omega`` = log(R_sᵀ R_g) (B, 3)). ``weights`` (B, 6, K),
    edgels ``positions``/``directions`` (3, B, E') (coordinates first, see :meth:`NumpyGrasp.fields`)
    with masks ``valid``, ``object`` (B, E')."""

    stage: np.ndarray
    stage_time: np.ndarray
    y: np.ndarray
    z: np.ndarray
    t: np.ndarray
    goal: np.ndarray
    amplitude: np.ndarray
    weights: np.ndarray
    frame: np.ndarray
    start_rot: np.ndarray
    omega: np.ndarray
    euler: np.ndarray
    base_cmd: np.ndarray
    flex_cmd: np.ndarray
    stalled: np.ndarray
    squeeze: np.ndarray
    positions: np.ndarray
    directions: np.ndarray
    valid: np.ndarray
    object: np.ndarray
    reactive: np.ndarray
    preshape: np.ndarray
    used_line: np.ndarray
    feasible: np.ndarray
    object_z0: np.ndarray
    theta0: np.ndarray
    theta1: np.ndarray
    rise: np.ndarray
    touching: np.ndarray
    clutter_contact: np.ndarray
    object_contact: np.ndarray
    support_contact: np.ndarray
    clutter_steps: np.ndarray

    @property
    def size(self) -> int:
        return int(self.stage.shape[0])

    def copy(self) -> NumpyState:
        return NumpyState(**{f.name: np.array(getattr(self, f.name)) for f in dataclasses.fields(self)})


# -- the policy --------------------------------------------------------------------------------


class NumpyGrasp:
    """``ReactiveGrasp.act`` and ``outcome`` in NumPy for B attempts at once (module docstring).

    Args:
      config: the controller's :class:`~mpjax.grasping.controller.ControllerConfig`.
      params: the batch's shared :class:`~mpjax.grasping.controller.ControllerParams` (the strength
        weights and the detractor constants are read from it; the demonstration's DMP enters
        through the converted state).
      field_dtype: float32 (default) or float64, the detractor fields' precision.
      nthread: threads over which the reach fields' blocks run (1: the calling thread only).

    Raises:
      ValueError: a config that is not a ControllerConfig or whose DMP the port does not cover, a
        field_dtype other than float32/float64, nthread < 1.
    """

    def __init__(
        self, config: C.ControllerConfig, params: C.ControllerParams, field_dtype: Any = np.float32, nthread: int = 1
    ):
        if not isinstance(config, C.ControllerConfig):
            raise ValueError(f"config={config!r}: allowed is a controller.ControllerConfig")
        self.dtype = np.dtype(field_dtype)
        if self.dtype not in (np.float32, np.float64):
            raise ValueError(f"field_dtype={field_dtype!r}: allowed are float32 and float64")
        self.config = cfg = config
        dc = cfg.dmp
        if dc.formulation != "amplitude" or dc.integrator != "exact" or dc.phase_lead != 0 or dc.centers != "time":
            raise ValueError(f"config.dmp={dc!r}: the port covers the amplitude form, exact step, time centres only")
        f64 = lambda a: np.asarray(a, np.float64)  # noqa: E731
        # the basis of dmp.basis_centers_widths (time-type centres)
        i = np.arange(dc.n_basis) / (dc.n_basis - 1)
        self.centers = dc.phase_end**i
        h = -math.log(dc.overlap) / np.abs(np.diff(self.centers)) ** 2
        self.widths = np.concatenate([h, h[-1:]])
        # the exact discretisation of dmp.discretize at τ = config.tau (init sets every attempt's τ to it)
        ab, az = dc.alpha_z * dc.beta_z, dc.alpha_z
        e = scipy.linalg.expm(np.array([[0.0, 1.0, 0.0], [-ab, -az, 1.0], [0.0, 0.0, 0.0]]) * (dc.dt / cfg.tau))
        self.a, self.gamma = e[:2, :2], e[:2, 2]
        self.ab = ab
        self.reach_w = f64(params.reach_strength)
        self.finger_w = f64(params.finger_strength)
        det = params.detractor
        self.relevance = np.asarray(det.relevance, self.dtype)
        self.finger_scale, self.finger_length = float(det.finger_scale), float(det.finger_length)
        self.scene_scale, self.scene_length = float(det.scene_finger_scale), float(det.scene_finger_length)
        self.reach_scale, self.reach_length = float(det.reach_scale), float(det.reach_length)
        act = cfg.actuators
        self.base_idx, self.flex_idx = np.asarray(act.base), np.asarray(act.flex)
        self.press = f64(cfg.press)
        self.nthread = int(nthread)
        if self.nthread < 1:
            raise ValueError(f"nthread={nthread!r}: allowed is an integer ≥ 1")
        self._pool: concurrent.futures.ThreadPoolExecutor | None = None

    def close(self) -> None:
        """Stop the fields' thread pool (a later call starts a new one)."""
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    # -- conversion --------------------------------------------------------------------------
    def state(self, st: C.ControllerState, reactive: Any) -> NumpyState:
        """The NumPy state of a batched JAX :class:`ControllerState` (a leading B axis, e.g. from
        ``vmap(policy.init)``); ``reactive`` (B,) the attempts' ``Attempt.reactive``."""
        h = jax.tree.map(np.asarray, st)
        if np.ndim(h.stage) != 1:
            raise ValueError(f"state.stage has shape {np.shape(h.stage)}: allowed is a batched state, (B,)")
        b = h.stage.shape[0]
        tau = np.asarray(h.motion_params.tau, np.float64)
        if not np.allclose(tau, self.config.tau, rtol=1e-6):
            raise ValueError(
                f"state.motion_params.tau={tau!r}: allowed is config.tau={self.config.tau} for every attempt"
            )
        f = lambda a: np.array(a, np.float64)  # noqa: E731  (a copy: the state is updated in place)
        # valid edgels first (a stable order), then cut to the largest valid count of the batch
        valid = np.asarray(h.edgels.valid, bool)
        order = np.argsort(~valid, axis=1, kind="stable")
        n = max(1, int(valid.sum(axis=1).max()))
        order = order[:, :n]

        def take(a: np.ndarray) -> np.ndarray:
            return np.take_along_axis(a, order.reshape(order.shape + (1,) * (a.ndim - 2)), axis=1)

        valid_c = take(valid)
        start_rot, goal_rot = f(h.start_rot), f(h.goal_rot)
        return NumpyState(
            stage=np.asarray(h.stage, np.int32).copy(),
            stage_time=f(h.stage_time),
            y=f(h.motion.y),
            z=f(h.motion.z),
            t=f(h.motion.t),
            goal=f(h.motion_params.goal),
            amplitude=f(h.motion_params.amplitude),
            weights=f(h.motion_params.weights),
            frame=f(h.frame),
            start_rot=start_rot,
            omega=log_so3(np.swapaxes(start_rot, 1, 2) @ goal_rot),
            euler=f(h.euler),
            base_cmd=f(h.base_cmd),
            flex_cmd=f(h.flex_cmd),
            stalled=np.asarray(h.stalled, bool).copy(),
            squeeze=f(h.squeeze),
            positions=np.ascontiguousarray(np.moveaxis(take(h.edgels.positions), 2, 0), self.dtype),
            directions=np.ascontiguousarray(np.moveaxis(take(h.edgels.directions), 2, 0), self.dtype),
            valid=valid_c,
            object=valid_c & (take(h.edgels.source) == edges.OBJECT),
            reactive=np.broadcast_to(f(reactive), (b,)).copy(),
            preshape=f(h.preshape),
            used_line=np.asarray(h.used_line, bool).copy(),
            feasible=np.asarray(h.feasible, bool).copy(),
            object_z0=f(h.object_z0),
            theta0=f(h.theta0),
            theta1=f(h.theta1),
            rise=f(h.rise),
            touching=np.asarray(h.touching, bool).copy(),
            clutter_contact=np.asarray(h.clutter_contact, bool).copy(),
            object_contact=np.asarray(h.object_contact, bool).copy(),
            support_contact=np.asarray(h.support_contact, bool).copy(),
            clutter_steps=np.asarray(h.clutter_steps, np.int32).copy(),
        )

    # -- pieces --------------------------------------------------------------------------------
    def basis(self, x: np.ndarray) -> np.ndarray:
        """ψ(x) x / Σψ (B, K) of phases x (B,)."""
        psi = np.exp(-self.widths * (x[:, None] - self.centers) ** 2)
        return psi * x[:, None] / psi.sum(axis=1, keepdims=True)

    def _weights(self, qrel: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The NW blend's weights r (b, p, E') over the masked edgels and their sum (b, p) (0 where
        none is masked in): qrel (b, p, E') the relevance quadratic forms, mask (b, 1, E')."""
        q = np.where(mask, qrel, np.inf)
        qmin = q.min(axis=-1, keepdims=True)
        qmin = np.where(np.isfinite(qmin), qmin, 0.0)  # none masked in: every weight is 0 below
        r = np.exp(qmin - q)  # shifted by the nearest: the same ratio, no underflow (reactive._blend)
        return r, r.sum(axis=-1)

    def fields(self, st: NumpyState, obs: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(push (b, 3) the task-frame reach acceleration summed over the P hand points, scene
        finger field (b, 3), object finger field (b, 3)) for the attempts ``rows`` (b,).

        Coordinates first: (3, b, P, E') planes, so that the sums over x, y, z are two additions of
        whole planes (a NumPy reduction over a trailing axis of 3 is several times slower)."""
        v, e = st.positions[:, rows, None, :], st.directions[:, rows, None, :]  # (3, b, 1, E')
        valid, obj = st.valid[rows, None, :], st.object[rows, None, :]  # (b, 1, E')
        palm = obs[rows, C.HAND[0] : C.HAND[0] + 3][:, None, :]
        points = np.concatenate([palm, obs[rows, C.TIPS[0] : C.TIPS[1]].reshape(-1, 3, 3)], axis=1).astype(self.dtype)
        diff = np.moveaxis(points, 2, 0)[..., None] - v  # (3, b, P, E'): q − v_i
        along = diff[0] * e[0] + diff[1] * e[1] + diff[2] * e[2]
        perp = diff - e * along
        h = self.relevance
        qrel = h[0] * diff[0] ** 2 + h[1] * diff[1] ** 2 + h[2] * diff[2] ** 2  # (b, P, E')
        d2 = perp[0] ** 2 + perp[1] ** 2 + perp[2] ** 2
        sd2 = self.reach_length**2
        r, total = self._weights(qrel, valid)
        w = r * np.exp(-0.5 * d2 / sd2)
        world = (w * perp).sum(axis=-1)  # (3, b, P): Σ r_i c_i, up to ϱ/σ_d² and the normaliser
        world *= (self.reach_scale / sd2) / np.where(total > 0, total, 1.0)
        world = np.where(total > 0, world, 0.0)
        acc = np.einsum("bji,jbp->bpi", st.frame[rows].astype(self.dtype), world)  # Rᵀ · push
        acc[..., 0] = 0.0  # the approach axis is left free
        push = acc.sum(axis=1)
        dist = np.sqrt(d2[:, 1:])  # fingertips: (b, 3, E')
        q_tips = qrel[:, 1:]

        def finger(mask, scale, length):
            # ρ eᶻ/(1 + eᶻ)² written as ρ e⁻ᶻ/(1 + e⁻ᶻ)² (the same function), which cannot overflow
            emz = np.exp(-np.minimum(dist / length, EXP_CLIP))
            rr, tot = self._weights(q_tips, mask)
            out = (rr * (scale * emz / (1.0 + emz) ** 2)).sum(axis=-1) / np.where(tot > 0, tot, 1.0)
            return np.where(tot > 0, out, 0.0)

        return (
            push,
            finger(valid & ~obj, self.scene_scale, self.scene_length),
            finger(obj, self.finger_scale, self.finger_length),
        )

    def coupling(self, st: NumpyState, obs: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """c (b, 6) of the reach stage for the attempts ``rows``: at.reactive · [s_h push, flex_acc]."""
        cfg = self.config
        x = np.exp(-cfg.alpha_x * st.t[rows] / cfg.tau)
        phi = self.basis(x)
        s_h = np.maximum(phi @ self.reach_w, 0.0)[:, None]
        s_f = np.maximum(phi @ self.finger_w, 0.0)[:, None]
        out = np.empty((rows.size, 6))

        def block(lo: int) -> None:  # a block of attempts (module docstring), not a single one
            sl = slice(lo, lo + BLOCK)
            push, scene, obj = self.fields(st, obs, rows[sl])
            out[sl, :3] = s_h[sl] * push
            out[sl, 3:] = (s_h[sl] + s_f[sl]) * scene - s_f[sl] * obj

        starts = range(0, rows.size, BLOCK)
        if self.nthread > 1 and len(starts) > 1:  # NumPy's loops release the GIL: blocks run side by side
            if self._pool is None:
                self._pool = concurrent.futures.ThreadPoolExecutor(self.nthread)
            list(self._pool.map(block, starts))
        else:
            for lo in starts:
                block(lo)
        return st.reactive[rows, None] * out

    # -- the stages ------------------------------------------------------------------------------
    def _reach(self, st: NumpyState, obs: np.ndarray, rows: np.ndarray) -> None:
        cfg = self.config
        c = self.coupling(st, obs, rows)
        y, z, t = st.y[rows], st.z[rows], st.t[rows]
        x_mid = np.exp(-cfg.alpha_x * (t + 0.5 * cfg.dt) / cfg.tau)
        forcing = np.einsum("bdk,bk->bd", st.weights[rows], self.basis(x_mid))
        u = self.ab * st.goal[rows] + st.amplitude[rows] * forcing + cfg.tau**2 * c
        y_new = self.a[0, 0] * y + self.a[0, 1] * z + self.gamma[0] * u
        z_new = self.a[1, 0] * y + self.a[1, 1] * z + self.gamma[1] * u
        t_new = t + cfg.dt
        m = _minimum_jerk(t_new / (cfg.orient_end * cfg.tau))
        rot = st.start_rot[rows] @ exp_so3(m[:, None] * st.omega[rows])
        euler = matrix_to_euler(rot, st.euler[rows])
        base = np.concatenate([np.einsum("bij,bj->bi", st.frame[rows], y_new[:, :3]), euler], axis=1)
        done = t_new >= cfg.tau + cfg.settle - 0.5 * cfg.dt
        st.y[rows], st.z[rows], st.t[rows] = y_new, z_new, t_new
        st.euler[rows] = euler
        st.base_cmd[rows] = base
        st.flex_cmd[rows] = np.clip(y_new[:, 3:], 0.0, cfg.finger.max_flex)
        st.stage[rows] = np.where(done, C.CLOSE, C.REACH)
        st.stage_time[rows] = np.where(done, 0.0, st.stage_time[rows] + cfg.dt)

    def _close(self, st: NumpyState, obs: np.ndarray, rows: np.ndarray) -> None:
        cfg = self.config
        flex = obs[rows, C.FLEX[0] : C.FLEX[1]]
        stalled = st.stalled[rows] | (st.flex_cmd[rows] - flex > cfg.stall_lag)
        cmd = np.where(stalled, flex + self.press, st.flex_cmd[rows] + cfg.close_rate * cfg.dt)
        cmd = np.minimum(cmd, cfg.finger.max_flex)
        at_limit = cmd >= cfg.finger.max_flex - 1e-6
        t = st.stage_time[rows] + cfg.dt
        closed = np.all(stalled | at_limit, axis=1)
        settled = np.where(closed, st.squeeze[rows] + cfg.dt, 0.0)
        done = (settled >= cfg.squeeze_time - 0.5 * cfg.dt) | (t >= cfg.close_max - 0.5 * cfg.dt)
        st.flex_cmd[rows], st.stalled[rows], st.squeeze[rows], st.theta0[rows] = cmd, stalled, settled, flex
        st.stage[rows] = np.where(done, C.LIFT, C.CLOSE)
        st.stage_time[rows] = np.where(done, 0.0, t)

    def _lift(self, st: NumpyState, obs: np.ndarray, rows: np.ndarray) -> None:
        cfg = self.config
        t0 = st.stage_time[rows]
        t = t0 + cfg.dt
        dz = cfg.lift_height * _minimum_jerk(t / cfg.lift_time) - cfg.lift_height * _minimum_jerk(t0 / cfg.lift_time)
        st.base_cmd[rows, 2] += dz
        done = t >= cfg.lift_time + cfg.hold_time - 0.5 * cfg.dt
        o = obs[rows]
        st.theta1[rows] = o[:, C.FLEX[0] : C.FLEX[1]]
        st.rise[rows] = o[:, C.OBJECT[0] + 2] - st.object_z0[rows]
        st.touching[rows] = o[:, C.FLAG[0] + 1 : C.FLAG[0] + 5] > 0.5
        st.stage[rows] = np.where(done, C.DONE, C.LIFT)
        st.stage_time[rows] = t

    def act(self, st: NumpyState, obs: np.ndarray) -> tuple[np.ndarray, NumpyState]:
        """One control step of B attempts: (commands (B, nu), the next state); ``st`` is updated in
        place and returned (:meth:`NumpyState.copy` first to keep it). ``obs`` (B, O)."""
        obs = np.asarray(obs, np.float64)
        if obs.shape != (st.size, C.OBS_SIZE):
            raise ValueError(f"obs has shape {obs.shape}: allowed is ({st.size}, {C.OBS_SIZE})")
        flags = obs[:, C.FLAG[0] : C.FLAG[1]] > 0.5
        reaching = st.stage == C.REACH
        st.clutter_contact |= reaching & flags[:, 0]
        st.object_contact |= reaching & flags[:, 1:4].any(axis=1)
        st.support_contact |= reaching & flags[:, 5]
        st.clutter_steps += (reaching & flags[:, 0]).astype(np.int32)
        stage = np.clip(st.stage, 0, 3)  # the branch of the stage before this step, as lax.switch
        for which, run in ((C.REACH, self._reach), (C.CLOSE, self._close), (C.LIFT, self._lift)):
            rows = np.flatnonzero(stage == which)
            if rows.size:
                run(st, obs, rows)
        a = self.config.actuators
        ctrl = np.zeros((st.size, a.nu))
        ctrl[:, self.base_idx] = st.base_cmd
        ctrl[:, self.flex_idx] = st.flex_cmd
        ctrl[:, a.spread] = self.config.spread
        return ctrl, st

    def outcome(self, st: NumpyState, finite: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """:func:`controller.outcome`'s fields as NumPy arrays (B,)."""
        cfg = self.config
        finished = (st.stage == C.DONE) & st.feasible
        if finite is not None:
            finished = finished & finite
        on_object = st.touching[:, :3].sum(axis=1)
        motion = np.abs(st.theta1 - st.theta0).sum(axis=1)
        success = finished & (st.rise >= cfg.min_rise) & (on_object >= 2)
        return {
            "reward": np.where(success, np.exp(-motion / cfg.reward_scale), 0.0),
            "success": success,
            "rise": st.rise.copy(),
            "finger_motion": motion,
            "fingers_on_object": on_object,
            "clutter_contact": st.clutter_contact.copy(),
            "object_contact": st.object_contact.copy(),
            "support_contact": st.support_contact.copy(),
            "clutter_steps": st.clutter_steps.copy(),
            "used_line": st.used_line.copy(),
            "preshape": st.preshape.copy(),
            "feasible": st.feasible.copy(),
            "finished": finished,
        }


# -- MuJoCo C ---------------------------------------------------------------------------------


def _sensors(scene: Any) -> str:
    """The ``<sensor>`` block of the peer's model: tip positions (9) and the six contact flags'
    counts (one sensor per flag part; :data:`FLAG_SENSORS` says which flag each feeds)."""
    ids = scene.ids
    m = scene.mj_model
    import mujoco

    def name(kind, i):
        return mujoco.mj_id2name(m, kind, int(i))

    geom = mujoco.mjtObj.mjOBJ_GEOM
    lines = [
        f'<framepos name="tip{k}" objtype="site" objname="{name(mujoco.mjtObj.mjOBJ_SITE, s)}"/>'
        for k, s in enumerate(ids.tip_sites)
    ]

    def contact(flag: int, k: int, **sets: str) -> str:
        attrs = " ".join(f'{a}="{b}"' for a, b in sets.items())
        return f'<contact name="flag{flag}_{k}" {attrs} data="found"/>'

    hand = name(mujoco.mjtObj.mjOBJ_BODY, ids.hand_body)
    obj = name(mujoco.mjtObj.mjOBJ_BODY, ids.object_body)
    # 0: the hand (palm raft and fingers; the palm box has pairs with the table only) vs clutter
    lines += [contact(0, k, subtree1=hand, geom2=name(geom, g)) for k, g in enumerate(ids.clutter_geoms)]
    # 1–3: finger k's two links (the subtree of its proximal body) vs the object
    for k in range(3):
        prox = int(m.geom_bodyid[ids.finger_geoms[2 * k]])
        lines.append(contact(1 + k, 0, subtree1=name(mujoco.mjtObj.mjOBJ_BODY, prox), body2=obj))
    # 4: the palm (the hand body's own geoms) vs the object
    lines.append(contact(4, 0, body1=hand, body2=obj))
    # 5: the hand vs the support (the table, the paddle's riser)
    support = (ids.table_geom, *ids.riser_geoms)
    lines += [contact(5, k, subtree1=hand, geom2=name(geom, g)) for k, g in enumerate(support)]
    return "<sensor>\n" + "\n".join(lines) + "\n</sensor>\n"


def peer_model(scene: Any):
    """The scene's ``mujoco.MjModel`` with the observation's sensors added (module docstring), and
    (flag (F,) int: which of the 6 flags each contact sensor feeds), F the contact sensors."""
    import mujoco

    xml = scene.xml
    end = xml.rfind("</mujoco>")
    if end < 0:
        raise ValueError("scene.xml has no </mujoco>: allowed is a GraspScene's MJCF")
    model = mujoco.MjModel.from_xml_string(xml[:end] + _sensors(scene) + xml[end:])
    base = scene.mj_model
    for size in ("nq", "nv", "nu", "ngeom", "nbody", "npair", "neq"):
        if getattr(model, size) != getattr(base, size):  # pragma: no cover - sensors add none of these
            raise ValueError(f"the peer model's {size} differs from the scene's")
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_SENSOR, i) for i in range(model.nsensor)]
    flags = np.array([int(n[4]) for n in names if n.startswith("flag")])
    return model, flags


class MujocoPeer:
    """B grasp attempts with the NumPy controller on MuJoCo C (module docstring).

    Args:
      scenes: one :class:`tasks.grasp_scene.GraspScene` or several of one object and structure
        (clutter layouts, as ``grasp_task.scene_batch``); :meth:`run`'s ``which`` picks each
        attempt's.
      config, params: the controller's (as for ``grasp_task.run``).
      nthread: threads of ``mujoco.rollout`` and of the NumPy reach fields; default all host CPUs.
      task: the :class:`tasks.grasp_task.GraspTask` whose reset draws the placement (default
        ``grasp_task.make_task(scenes[0], config)``; e.g. one without placement noise).

    :meth:`run` takes the same episode keys and :class:`~mpjax.grasping.controller.Attempt` batch
    as ``grasp_task.run``: the same key gives the same placement noise and the same perception.

    Raises:
      ValueError: no scenes, or scenes of different objects, structures or start poses.
    """

    def __init__(
        self,
        scenes: Any,
        config: C.ControllerConfig,
        params: C.ControllerParams,
        nthread: int | None = None,
        task: Any = None,
    ):
        import mujoco
        from mujoco import rollout as mj_rollout

        from mpjax import rollout as engine
        from tasks import grasp_task

        scenes = [scenes] if hasattr(scenes, "mj_model") else list(scenes)
        if not scenes:
            raise ValueError("scenes=[]: allowed is a GraspScene or a non-empty sequence of them")
        built = [peer_model(sc) for sc in scenes]
        first = scenes[0]

        def structure(ids):  # clutter_active may differ (how many slots a seed fills); the rest may not
            return dataclasses.replace(ids, clutter_active=())

        for sc, (_, flags) in zip(scenes, built, strict=True):
            same_ids = structure(sc.ids) == structure(first.ids)
            same = sc.object == first.object and same_ids and np.array_equal(flags, built[0][1])
            if not same or not np.array_equal(sc.mj_model.qpos0, first.mj_model.qpos0):
                raise ValueError(
                    f"scenes of {sc.object!r} (seed {sc.seed}) and {first.object!r} (seed {first.seed}): allowed are "
                    "scenes of one object, one structure and one start pose"
                )
        self.scenes, self.config, self.params = scenes, config, params
        self.models = [m for m, _ in built]
        self.model, self.flag_of = built[0]
        self.task = grasp_task.make_task(first, config) if task is None else task
        self.policy = C.ReactiveGrasp(config)
        self.nthread = int(nthread or os.cpu_count() or 1)
        self.numpy = NumpyGrasp(config, params, nthread=self.nthread)
        self.frame_skip = self.task.config.frame_skip
        self.horizon = self.task.config.horizon
        # one MjData per thread serves every model: the scenes' sizes are the same
        self.datas = [mujoco.MjData(self.model) for _ in range(self.nthread)]
        self._scratch = mujoco.MjData(self.model)
        self._rollout = mj_rollout.Rollout(nthread=self.nthread)
        self.last_state: np.ndarray | None = None
        self.low, self.high = (np.asarray(b, np.float64) for b in (self.task.action_low, self.task.action_high))
        m = self.model
        spec = mujoco.mjtState
        self._qpos0 = mujoco.mj_stateSize(m, spec.mjSTATE_TIME)
        self._qvel0 = self._qpos0 + m.nq
        self.nstate = mujoco.mj_stateSize(m, spec.mjSTATE_FULLPHYSICS)
        ids = first.ids
        self._hand = self._qpos0 + np.asarray(ids.hand_qpos)
        self._flex = self._qpos0 + np.asarray(ids.flex_qpos)
        self._flex_vel = self._qvel0 + np.asarray(ids.flex_dof)
        self._object = self._qpos0 + ids.object_qpos + np.arange(7)
        self._tips = np.arange(9)  # the framepos sensors come first
        self._counts = 9 + np.arange(self.flag_of.size)
        fold = engine._INIT_FOLD
        task = self.task

        def prepare(key):  # the engine's keys: (reset, run) split; init gets fold_in(run, 2³¹ − 1)
            reset_key, run_key = jax.random.split(key)
            return task.initial(reset_key)[0], jax.random.fold_in(run_key, fold)

        self._prepare = jax.jit(jax.vmap(prepare))
        self._init = jax.jit(jax.vmap(self.policy.init, in_axes=(0, (None, 0), 0)))

    def close(self) -> None:
        """Stop the thread pools (rollout's and the NumPy fields')."""
        self._rollout.close()
        self.numpy.close()

    # -- observation -------------------------------------------------------------------------------
    def observe(self, state: np.ndarray, sensordata: np.ndarray) -> np.ndarray:
        """(B, O) observations from FULLPHYSICS states (B, nstate) and sensordata (B, nsensordata)."""
        counts = sensordata[:, self._counts] > 0.5
        flags = np.zeros((state.shape[0], 6), bool)
        for k in range(6):
            flags[:, k] = counts[:, self.flag_of == k].any(axis=1)
        return np.concatenate(
            [
                state[:, self._hand],
                state[:, self._flex],
                state[:, self._flex_vel],
                state[:, self._object],
                sensordata[:, self._tips],
                flags.astype(np.float64),
            ],
            axis=1,
        )

    def _which(self, which: Any, b: int) -> np.ndarray:
        idx = np.zeros(b, int) if which is None else np.asarray(which)
        ok = idx.shape == (b,) and np.issubdtype(idx.dtype, np.integer)
        if not ok or idx.min() < 0 or idx.max() >= len(self.models):
            raise ValueError(f"which={which!r}: allowed is a ({b},) array of ints in 0..{len(self.models) - 1}")
        return idx

    def begin(self, keys: jax.Array, batch: C.Attempt, which: Any = None) -> tuple[np.ndarray, np.ndarray, NumpyState]:
        """(states (B, nstate), observations (B, O), NumPy controller state) at the start of B
        attempts: the task's reset (placement noise), ``mj_forward`` per attempt (a one-off pass
        for the first observation), the JAX ``init`` (perception)."""
        import mujoco

        qpos, init_keys = self._prepare(keys)
        qpos = np.asarray(qpos, np.float64)
        b, d = qpos.shape[0], self._scratch
        idx = self._which(which, b)
        states = np.empty((b, self.nstate))
        sens = np.empty((b, self.model.nsensordata))
        spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        for i in range(b):  # the reset's forward pass; the steps below run in mujoco.rollout
            m = self.models[idx[i]]
            mujoco.mj_resetData(m, d)
            d.qpos[:] = qpos[i]
            mujoco.mj_forward(m, d)
            mujoco.mj_getState(m, d, states[i], spec)
            sens[i] = d.sensordata
        obs = self.observe(states, sens)
        st = self._init(init_keys, (self.params, batch), jax.numpy.asarray(obs, jax.numpy.float32))
        return states, obs, self.numpy.state(st, batch.reactive)

    def run(
        self, keys: jax.Array, batch: C.Attempt, which: Any = None, horizon: int | None = None
    ) -> dict[str, np.ndarray]:
        """B attempts (``which`` (B,): each one's scene, default the first) over ``horizon``
        control steps (default the task's): the outcome's fields (:meth:`NumpyGrasp.outcome`),
        plus ``finite`` (B,) bool."""
        horizon = self.horizon if horizon is None else int(horizon)
        if horizon < 1:
            raise ValueError(f"horizon={horizon!r}: allowed is an integer ≥ 1")
        state, obs, st = self.begin(keys, batch, which)
        idx = self._which(which, state.shape[0])
        b, k, nu = state.shape[0], self.frame_skip, self.model.nu
        models = [self.models[i] for i in idx]
        out_state = np.empty((b, k, self.nstate))
        out_sens = np.empty((b, k, self.model.nsensordata))
        ctrl = np.empty((b, k, nu))
        for _ in range(horizon):
            u, st = self.numpy.act(st, obs)
            ctrl[:] = np.clip(u, self.low, self.high)[:, None, :]  # the engine clips; held over the frame skip
            self._rollout.rollout(
                models, self.datas, state, ctrl, nstep=k, state=out_state, sensordata=out_sens, skip_checks=True
            )
            state = np.ascontiguousarray(out_state[:, -1])
            obs = self.observe(state, out_sens[:, -1])
        finite = np.all(np.isfinite(state), axis=1)
        self.last_state = state  # (B, nstate) the final states (tests read the sensors there)
        out = self.numpy.outcome(st, finite)
        out["finite"] = finite
        return out
