"""MuJoCo MJX behind the task protocol: MJCF loading, MJX tasks, pushes, contacts, randomisation.

Notation: nq, nv, nu the sizes of qpos, qvel and ctrl; k the frame skip (control dt =
k × physics dt); B a batch of models or episodes.

* :func:`load_mjcf` / :func:`put_model` -- MJCF (file or XML string) → ``mujoco.MjModel`` →
  ``mjx.Model``, with errors that name the file and repeat MuJoCo's message.
* :class:`MjxTask` -- a task whose ``reset``/``step`` wrap ``mjx.step``: actions are clipped to
  the actuators' ``ctrlrange`` and applied for k physics steps; observations are chosen
  from qpos, qvel, sensordata and site positions. Subclasses define rewards, termination
  and initial states (:meth:`MjxTask.initial`, :meth:`MjxTask.outcome`).
* :class:`MirrorTask` -- an MJX task that takes the *semantics* (initial states, control
  noise, state limits, reward, termination, observation, terminal reward) of an analytic
  task and only replaces its physics; the ``*-mjx`` tasks are mirrors, so learners see the
  same state layout and rewards on either backend.
* :func:`push_velocity_jump` -- Δq̇ = M(q)⁻¹ J_p(q)ᵀ F of an impulse F (N·s) at a body point.
* :func:`contacts` -- which geoms touch and the contact forces.
* :func:`randomize` -- batch only the ``mjx.Model`` fields asked for, and the ``in_axes`` that
  vmap (and :func:`mpjax.rollout.rollout_batch`'s ``task_axes``) need for them.

MJX settings chosen for the planar tasks (see the assets' ``<option>``): contacts and
constraints disabled (the chains are pinned at their base; joint ranges are termination
conditions, not stops), so no solver iterations run; RK4 with the same physics step as the
analytic model's sub-step. Timing runs set ``JAX_DEFAULT_MATMUL_PRECISION=highest`` (MJX on
GPUs otherwise multiplies in TF32).
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import io
import os
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import Any, TypeVar, cast

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import DTypeLike

from mpjax._struct import config_dataclass, pytree_dataclass, static_field
from mpjax.task import TaskBase, TaskState, resolve_dtype
from mpjax.types import EpisodeEnd, Key, PyTree

OBSERVABLES = ("qpos", "qvel", "sensordata", "site_xpos")

# MuJoCo ships no type information: ``mjx.Model``, ``mjx.Data`` and ``mujoco.MjModel`` are
# ``Any`` to the type checker; the names below say which one a function takes.
MjxModel = Any
MjxData = Any
MjModel = Any

_F = TypeVar("_F", bound=Callable[..., Any])


@functools.cache
def mjx() -> ModuleType:
    """``mujoco.mjx``, imported once with its warp notices (printed to stdout) silenced."""
    with contextlib.redirect_stdout(io.StringIO()):
        from mujoco import mjx as module
    return module


def _mjx_numerics(fn: _F) -> _F:
    """Run ``fn`` with NumPy rank promotion allowed: MJX relies on implicit broadcasting,
    which strict callers (this project's tests) otherwise turn into errors."""

    @functools.wraps(fn)
    def wrapped(*args: Any, **kwargs: Any) -> Any:
        with jax.numpy_rank_promotion("allow"):
            return fn(*args, **kwargs)

    return cast(_F, wrapped)  # functools.wraps keeps fn's signature


@_mjx_numerics
def step(model: MjxModel, data: MjxData) -> MjxData:
    """``mjx.step``: one physics step."""
    return mjx().step(model, data)


@_mjx_numerics
def forward(model: MjxModel, data: MjxData) -> MjxData:
    """``mjx.forward``: kinematics, mass matrix, forces and accelerations of ``data``."""
    return mjx().forward(model, data)


@_mjx_numerics
def make_data(model: MjxModel) -> MjxData:
    """``mjx.make_data``: a fresh ``mjx.Data`` at ``qpos0``."""
    return mjx().make_data(model)


def load_mjcf(source: str | os.PathLike) -> MjModel:
    """Load an MJCF model from a file path or an XML string.

    Raises:
      FileNotFoundError: the path does not exist (the message names it).
      ValueError: MuJoCo rejected the XML (the message names the file and repeats MuJoCo's).
    """
    import mujoco

    text = str(source)
    if text.lstrip().startswith("<"):
        try:
            return mujoco.MjModel.from_xml_string(text)
        except ValueError as err:
            raise ValueError(f"invalid MJCF XML string: {err}") from None
    path = Path(source)
    if not path.is_file():
        raise FileNotFoundError(f"MJCF file {path} does not exist")
    try:
        return mujoco.MjModel.from_xml_path(str(path))
    except ValueError as err:
        raise ValueError(f"could not load MJCF file {path}: {err}") from None


def put_model(mj_model: MjModel) -> MjxModel:
    """``mjx.Model`` (pure JAX implementation) of a ``mujoco.MjModel``."""
    return mjx().put_model(mj_model, impl="jax")


# ---------------------------------------------------------------------------------------
# Pushes and contacts


@_mjx_numerics
def push_velocity_jump(model: MjxModel, data: MjxData, body_id: int, point: jax.Array, impulse: jax.Array) -> jax.Array:
    """Δq̇ (nv,) of an impulse (3,) N·s at a world point (3,) on body ``body_id``.

    Δq̇ = M(q)⁻¹ J_p(q)ᵀ F, with M and J_p evaluated on ``data`` (which must have been
    through ``mjx.forward`` or ``mjx.step``).
    """
    m = mjx()
    jacp, _ = m.jac(model, data, point, body_id)  # (nv, 3)
    return jnp.linalg.solve(m.full_m(model, data), jacp @ impulse)


def body_point(data: MjxData, body_id: int, local_point: jax.Array) -> jax.Array:
    """World position (3,) of a point given in the frame of body ``body_id``."""
    return data.xpos[body_id] + data.xmat[body_id] @ local_point


def contact_slots(data: MjxData) -> tuple[Any, jax.Array]:
    """(MJX's contact arrays, active (ncon,) bool: penetrating or within margin), without the
    contact forces :func:`contacts` computes (cheap enough for every step of a rollout)."""
    contact = data._impl.contact if hasattr(data, "_impl") else data.contact  # MJX >= 3.3 keeps it in _impl
    return contact, contact.dist <= contact.includemargin


@_mjx_numerics
def contacts(model: MjxModel, data: MjxData) -> dict[str, jax.Array]:
    """The contacts of ``data`` (after collision detection).

    Returns a dict of arrays over MJX's fixed contact slots (ncon,): ``geom1``, ``geom2``
    (int), ``active`` (bool: penetrating or within margin), ``dist`` and ``force`` (ncon, 6)
    (normal and tangential force, then torques, in the contact frame; zero when inactive).
    """
    contact, active = contact_slots(data)
    ncon = contact.dist.shape[0]
    if ncon == 0:
        force = jnp.zeros((0, 6), contact.dist.dtype)
    else:
        from mujoco.mjx._src import support  # MJX has no public contact-force API

        # the contact's constraint address is static, so the slots are unrolled
        force = jnp.stack([support.contact_force(model, data, i) for i in range(ncon)])
        force = jnp.where(active[:, None], force, 0.0)
    return {"geom1": contact.geom1, "geom2": contact.geom2, "active": active, "dist": contact.dist, "force": force}


def geoms_touch(model: MjxModel, data: MjxData, geom_a: int, geom_b: int) -> jax.Array:
    """() bool: an active contact between the two geoms (either order)."""
    c = contacts(model, data)
    pair = ((c["geom1"] == geom_a) & (c["geom2"] == geom_b)) | ((c["geom1"] == geom_b) & (c["geom2"] == geom_a))
    return jnp.any(pair & c["active"])


# ---------------------------------------------------------------------------------------
# Domain randomisation


def _get_field(obj: Any, dotted: str) -> Any:
    for part in dotted.split("."):
        if not hasattr(obj, part):
            raise ValueError(f"mjx.Model has no field {dotted!r}")
        obj = getattr(obj, part)
    return obj


def _set_field(obj: Any, dotted: str, value: Any) -> Any:
    head, _, rest = dotted.partition(".")
    if not rest:
        return obj.replace(**{head: value})
    return obj.replace(**{head: _set_field(getattr(obj, head), rest, value)})


def randomize(model: MjxModel, fields: dict[str, Any]) -> tuple[MjxModel, PyTree]:
    """Batch the named fields of an ``mjx.Model``; every other field stays shared.

    Args:
      model: an ``mjx.Model``.
      fields: dotted field name (``"body_mass"``, ``"dof_damping"``, ``"opt.gravity"``) →
        values of shape (B, *field.shape), the same B for all.

    Returns:
      ``(batched_model, in_axes)``: the model with those fields batched, and a pytree of
      the model's structure with 0 at the batched fields and None elsewhere.

    Raises:
      ValueError: unknown field, shape mismatch or inconsistent B.
    """
    if not fields:
        raise ValueError("randomize: fields must name at least one mjx.Model field")
    axes = jax.tree.map(lambda _: None, model)
    sizes = set()
    for name, values in fields.items():
        current = jnp.asarray(_get_field(model, name))
        values = jnp.asarray(values, current.dtype)
        if values.shape[1:] != current.shape:
            raise ValueError(f"randomize: {name!r} values must have shape (B, {current.shape}); got {values.shape}")
        sizes.add(values.shape[0])
        model = _set_field(model, name, values)
        axes = _set_field(axes, name, 0)
    if len(sizes) != 1:
        raise ValueError(f"randomize: every field needs the same batch size B; got {sorted(sizes)}")
    return model, axes


# ---------------------------------------------------------------------------------------
# Tasks


@config_dataclass
class MjxConfig:
    """Static configuration of an MJX task.

    Attributes:
      name: registry name.
      horizon: control steps per episode.
      frame_skip: physics steps per control step (control dt = frame_skip × timestep).
      observe: which of ``qpos``, ``qvel``, ``sensordata``, ``site_xpos`` the observation
        concatenates (mirror tasks use their analytic task's observation instead).
      dtype: ``"float32"`` or ``"float64"``.
      timestep: the model's physics step (s), kept here so that ``dt`` is a Python float under
        ``jit`` (the model's own ``opt.timestep`` is traced there); 0 reads it from the model.
    """

    name: str = "mjx-task"
    horizon: int = 100
    frame_skip: int = 1
    observe: tuple[str, ...] = ("qpos", "qvel")
    dtype: str = "float32"
    timestep: float = 0.0

    def validate(self) -> None:
        if not isinstance(self.horizon, int) or self.horizon < 1:
            raise ValueError(f"horizon={self.horizon!r} must be an integer >= 1")
        if not isinstance(self.frame_skip, int) or self.frame_skip < 1:
            raise ValueError(f"frame_skip={self.frame_skip!r} must be an integer >= 1")
        unknown = [o for o in self.observe if o not in OBSERVABLES]
        if unknown or not self.observe:
            raise ValueError(f"observe={self.observe!r}: allowed entries are {', '.join(OBSERVABLES)}")


@pytree_dataclass
class MjxState:
    """State of an MJX task: the full ``mjx.Data``, the context (C,) and the step ``t``."""

    data: Any
    context: jax.Array
    t: jax.Array

    @property
    def x(self) -> jax.Array:
        """[qpos, qvel] (nq + nv,): the layout of the analytic chains."""
        return jnp.concatenate([self.data.qpos, self.data.qvel], axis=-1)


@pytree_dataclass
class MjxTask(TaskBase):
    """An MJX-backed task (generic). Subclass and override :meth:`initial`, :meth:`outcome`
    (and :meth:`terminal_reward`) to define a task; the defaults start from the model's
    ``qpos0`` at rest and pay no reward. ``spec`` and ``check_action`` come from
    :class:`mpjax.task.TaskBase`, shared with the analytic tasks.
    """

    config: MjxConfig = static_field()
    model: MjxModel
    action_low: jax.Array  # (nu,) = the actuators' ctrlrange
    action_high: jax.Array

    backend = "mjx"
    action_size_note = " (the model's nu)"

    # -- sizes --------------------------------------------------------------------------
    @property
    def name(self) -> str:
        return self.config.name

    @property
    def action_dim(self) -> int:
        return self.model.nu

    @property
    def context_dim(self) -> int:
        return 0

    @property
    def state_dim(self) -> int:
        return self.model.nq + self.model.nv

    @property
    def obs_dim(self) -> int:
        data = jax.eval_shape(lambda: self.reset(jax.random.PRNGKey(0)))
        return jax.eval_shape(self.observe, data).shape[0]

    @property
    def dt(self) -> float:
        step = self.config.timestep if self.config.timestep > 0 else float(self.model.opt.timestep)
        return step * self.config.frame_skip

    @property
    def dtype(self) -> DTypeLike:
        return self.action_low.dtype

    # -- the protocol -------------------------------------------------------------------
    def reset(self, key: Key) -> MjxState:
        qpos, qvel, context = self.initial(key)
        data = make_data(self.model).replace(qpos=qpos.astype(self.dtype), qvel=qvel.astype(self.dtype))
        data = forward(self.model, data)
        return MjxState(data=data, context=context, t=jnp.zeros((), jnp.int32))

    def step(self, key: Key, state: MjxState, action: jax.Array) -> tuple[MjxState, jax.Array, jax.Array]:
        """Clip, apply for ``frame_skip`` physics steps, then score. Returns
        ``(next_state, reward (), terminated () bool)``."""
        self.check_action(action)
        u = jnp.clip(action.astype(self.dtype), self.action_low, self.action_high)
        data = self.physics(state.data, self.applied_control(key, u))
        next_state = MjxState(data=data, context=state.context, t=state.t + 1)
        reward, terminated = self.outcome(state, u, next_state)
        return next_state, jnp.asarray(reward, self.dtype), jnp.asarray(terminated, bool)

    def observe(self, state: MjxState) -> jax.Array:
        parts = [getattr(state.data, name).reshape(-1) for name in self.config.observe]
        return jnp.concatenate([*parts, state.context])

    def terminal_reward(self, end: EpisodeEnd) -> jax.Array:
        return jnp.zeros((), self.dtype)

    def record_state(self, state: MjxState) -> TaskState:
        """What a full trajectory stores per step: [qpos, qvel], not the whole ``mjx.Data``."""
        return TaskState(x=state.x, context=state.context, t=state.t)

    # -- physics ------------------------------------------------------------------------
    def physics(self, data: MjxData, ctrl: jax.Array) -> MjxData:
        """``frame_skip`` calls of ``mjx.step`` with ``ctrl`` held."""
        data = data.replace(ctrl=ctrl)
        return jax.lax.fori_loop(0, self.config.frame_skip, lambda _, d: step(self.model, d), data)

    # -- hooks --------------------------------------------------------------------------
    def initial(self, key: Key) -> tuple[jax.Array, jax.Array, jax.Array]:
        """``(qpos (nq,), qvel (nv,), context (C,))``: the model's qpos0 at rest."""
        return (
            jnp.asarray(self.model.qpos0, self.dtype),
            jnp.zeros((self.model.nv,), self.dtype),
            jnp.zeros((self.context_dim,), self.dtype),
        )

    def applied_control(self, key: Key, u: jax.Array) -> jax.Array:
        return u

    def outcome(self, state: MjxState, u: jax.Array, next_state: MjxState) -> tuple[jax.Array, jax.Array]:
        return jnp.zeros((), self.dtype), jnp.zeros((), bool)

    # -- randomisation ------------------------------------------------------------------
    def randomized(self, fields: dict[str, Any]) -> tuple[MjxTask, PyTree]:
        """``(task, task_axes)`` with the named model fields batched (see :func:`randomize`);
        pass both to ``rollout_batch(keys, task, ..., task_axes=task_axes)``."""
        model, model_axes = randomize(self.model, fields)
        task = dataclasses.replace(self, model=model)
        axes = dataclasses.replace(jax.tree.map(lambda _: None, self), model=model_axes)
        return task, axes


def make_mjx_task(
    source: str | os.PathLike,
    *,
    name: str = "mjx-task",
    horizon: int = 100,
    frame_skip: int = 1,
    observe: tuple[str, ...] = ("qpos", "qvel"),
    dtype: str = "float32",
    cls: type[MjxTask] = MjxTask,
    **fields: Any,
) -> MjxTask:
    """Build an MJX task from an MJCF file or string; actions are bounded by ``ctrlrange``."""
    mj_model = load_mjcf(source)
    config = MjxConfig(
        name=name,
        horizon=horizon,
        frame_skip=frame_skip,
        observe=tuple(observe),
        dtype=dtype,
        timestep=float(mj_model.opt.timestep),
    )
    config.validate()
    jdtype = resolve_dtype(dtype)
    low, high = _ctrl_bounds(mj_model)
    return cls(
        config=config,
        model=put_model(mj_model),
        action_low=jnp.asarray(low, jdtype),
        action_high=jnp.asarray(high, jdtype),
        **fields,
    )


def _ctrl_bounds(mj_model: MjModel) -> tuple[np.ndarray, np.ndarray]:
    limited = np.asarray(mj_model.actuator_ctrllimited, bool)
    rng = np.asarray(mj_model.actuator_ctrlrange, np.float64).reshape(-1, 2)
    low = np.where(limited, rng[:, 0], -np.inf)
    high = np.where(limited, rng[:, 1], np.inf)
    return low, high


@pytree_dataclass
class MirrorTask(MjxTask):
    """MJX physics under the semantics of an analytic task (``base``).

    The MJCF's qpos/qvel must use the analytic state layout x = [q, q̇]; everything but
    the integration of the equations of motion comes from ``base``: initial states and
    context, control noise and saturation, state limits, reward, termination, observation
    and terminal reward.
    """

    base: Any = None

    @property
    def context_dim(self) -> int:
        return self.base.context_dim

    @property
    def obs_dim(self) -> int:
        return self.base.obs_dim

    @property
    def dt(self) -> float:
        return self.base.spec.dt

    def _view(self, state: MjxState | TaskState) -> TaskState:
        """The analytic task's view of an MJX state (or of its snapshot, already a view)."""
        return TaskState(x=state.x, context=state.context, t=state.t)

    def initial(self, key: Key) -> tuple[jax.Array, jax.Array, jax.Array]:
        x0, context = self.base.initial(key)
        nq = self.model.nq
        return x0[:nq], x0[nq:], context

    def applied_control(self, key: Key, u: jax.Array) -> jax.Array:
        return self.base.applied_control(key, u)

    def physics(self, data: MjxData, ctrl: jax.Array) -> MjxData:
        data = super().physics(data, ctrl)
        x = self.base.constrain(jnp.concatenate([data.qpos, data.qvel], axis=-1))
        return data.replace(qvel=x[self.model.nq :])

    def dynamics(self, x: jax.Array, u: jax.Array) -> jax.Array:
        """x' (S,): one control step of the MJX physics from the analytic state x (S,) = [q, q̇]
        under the control u (A,) — ``frame_skip`` ``mjx.step`` calls, then the base task's
        ``constrain`` — as a plain function of (x, u): what a planner (AICO) linearises by
        autodiff. The analytic counterpart is ``base.constrain(base.advance(base.derivative, x,
        u))``: like it, u is not saturated — the actuators' ``ctrlrange`` is switched off here
        (MuJoCo clamps a limited actuator's control, whose derivative is then 0: a planner's
        torque-limit penalty, not the model, keeps u in range; the task's ``step`` saturates
        through the base task's ``applied_control``)."""
        nq = self.model.nq
        free = self.model.replace(actuator_ctrllimited=np.zeros_like(self.model.actuator_ctrllimited))
        data = make_data(free).replace(
            qpos=x[:nq].astype(self.dtype), qvel=x[nq:].astype(self.dtype), ctrl=u.astype(self.dtype)
        )
        data = jax.lax.fori_loop(0, self.config.frame_skip, lambda _, d: step(free, d), data)
        x_next = self.base.constrain(jnp.concatenate([data.qpos, data.qvel], axis=-1))
        return x_next.astype(self.dtype)

    def linearize(self, xs: jax.Array, us: jax.Array, batching: str = "auto") -> tuple[jax.Array, jax.Array, jax.Array]:
        """``(A (T, S, S), B (T, S, A), a (T, S))`` of :meth:`dynamics` along xs (T, S), us (T, A):
        x' ≈ A x + B u + a — the ``linearization`` argument of :func:`mpjax.planning.aico.solve`.

        ``batching``: ``"vmap"`` (``vmap`` of ``jacfwd`` over the T points), ``"map"`` (one
        forward-mode column at a time, ``lax.map`` over points and columns) or ``"auto"`` (map on
        a CPU, vmap elsewhere). Why map on a CPU: MJX solves with its mass matrix by LAPACK, and
        jaxlib's (0.10.2) batched triangular solve fans out into XLA's intra-op thread pool from
        inside it; under ``vmap(jacfwd)`` every pool thread waits in ``lapack_strsm_ffi`` and the
        program never finishes (the 4-link twin, T = 500, a 2-core CPU; gdb). One column at a time
        solves unbatched: 4.2 s for T = 500 there, after a 55 s compilation."""
        if batching not in ("auto", "vmap", "map"):
            raise ValueError(f"batching={batching!r} is not known; allowed: auto, vmap, map")
        if batching == "auto":
            batching = "map" if jax.default_backend() == "cpu" else "vmap"
        n = xs.shape[-1]

        def affine(x, u, A, B):
            return A, B, self.dynamics(x, u) - A @ x - B @ u

        if batching == "vmap":
            A, B = jax.vmap(jax.jacfwd(self.dynamics, argnums=(0, 1)))(xs, us)
            return jax.vmap(affine)(xs, us, A, B)

        def one(xu):
            x, u = xu

            def column(v):
                return jax.jvp(self.dynamics, (x, u), (v[:n], v[n:]))[1]

            cols = jax.lax.map(column, jnp.eye(n + u.shape[-1], dtype=x.dtype))  # (S + A, S): ∂x'/∂(x, u) by rows
            return affine(x, u, cols[:n].T, cols[n:].T)

        return jax.lax.map(one, (xs, us))

    def outcome(self, state: MjxState, u: jax.Array, next_state: MjxState) -> tuple[jax.Array, jax.Array]:
        return self.base.outcome(self._view(state), u, next_state.x)

    def observe(self, state: MjxState) -> jax.Array:
        return self.base.observe(self._view(state))

    def terminal_reward(self, end: EpisodeEnd) -> jax.Array:
        view = EpisodeEnd(
            final_state=self._view(end.final_state),
            last_valid_state=self._view(end.last_valid_state),
            length=end.length,
            terminated=end.terminated,
        )
        return self.base.terminal_reward(view)


def analytic_task(task: Any) -> Any:
    """The analytic task behind ``task``: itself, or a :class:`MirrorTask`'s ``base`` (its
    parameters, limits, reward and the models that planners and inverse dynamics use)."""
    return task.base if isinstance(task, MirrorTask) else task


def with_task_params(task: Any, params: Any) -> Any:
    """``task`` with its analytic parameters replaced by ``params`` (a :class:`MirrorTask`:
    its ``base``'s). Only for the parameters the analytic semantics read — pushes, reward
    weights, control noise, limits: a mirror's MJX model was built from the physical ones
    (masses, lengths) and does not follow a change of them."""
    out: Any = task  # (pytree dataclasses' replace is added at runtime)
    if isinstance(task, MirrorTask):
        return out.replace(base=task.base.replace(params=params))
    return out.replace(params=params)
