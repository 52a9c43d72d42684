"""The task protocol's base implementation: state, config, the analytic base class, building.

A task bundles a dynamics model, a reward, action bounds, a horizon and dt, an initial
state / context distribution and the seed's constants. It is a pytree: its ``config``
(static, hashable: sizes, dt, integrator, switches) is part of the tree structure and its
``params`` (physical constants, cost weights, bounds: arrays) are leaves, so

    jax.vmap(lambda p: rollout(key, task.replace(params=p), ...))(batched_params)

is domain randomisation, and a jitted function taking a task recompiles only when the
config changes. The protocol itself is :class:`mpjax.types.Task`; this module is what the
analytic tasks (``tasks/``) and the MJX tasks (:mod:`mpjax.sim`) share:

* :class:`TaskState` -- ``state = TaskState(x, context, t)``: ``x`` (S,) the physical
  state in the layout the task documents, ``context`` (C,) situation variables drawn at
  reset (push force, target distance, wind), ``t`` () int32 steps taken.
* :func:`resolve_dtype` -- ``"float32"``/``"float64"`` to a jnp dtype, refusing float64
  without ``jax_enable_x64``.
* :class:`TaskConfig`, :class:`AnalyticTask` -- the static config every analytic task has
  and the base class implementing ``spec``/``reset``/``step``/``observe``/``check_action``
  over a continuous-time model.
* :class:`TaskEntry`, :func:`build_task` -- a registry entry and building a task from its
  seed constants plus overrides (the task registry itself lives in ``tasks/registry.py``).

Conventions shared by every analytic task:

* rewards are r_t = r(s_t, a_t, s_{t+1}) with state-cost terms evaluated at the pre-step
  state s_t (the MDP convention r(s, a)); episode-level terms go to ``terminal_reward``.
* actions are clipped to ``[action_low, action_high]``; the clipped action is what the
  reward charges and what the trajectory records. Control noise (where a task has it) is
  added after clipping and enters only the dynamics.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, ClassVar

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import DTypeLike

from mpjax._checks import check_choice, check_float, check_int
from mpjax._struct import config_dataclass, field_names, pytree_dataclass
from mpjax.dynamics.integrators import check_integrator, integrate
from mpjax.types import EpisodeEnd, Key, PyTree, TaskSpec

DTYPES = {"float32": jnp.float32, "float64": jnp.float64}


def resolve_dtype(name: str) -> DTypeLike:
    """The jnp dtype for ``"float32"``/``"float64"``; float64 needs ``jax_enable_x64``."""
    check_choice("dtype", name, tuple(DTYPES))
    # jax's Config sets its flags as attributes at import time; its type has no jax_enable_x64
    if name == "float64" and not jax.config.jax_enable_x64:  # type: ignore[attr-defined]
        raise ValueError("dtype='float64' needs 64-bit JAX: set JAX_ENABLE_X64=1 or use `with jax.enable_x64(True):`")
    return DTYPES[name]


@config_dataclass
class TaskConfig:
    """Static configuration every analytic task has.

    Attributes:
      horizon: control steps per episode (>= 1).
      dt: control step in seconds (> 0).
      integrator: ``"euler"``, ``"semi_implicit_euler"`` or ``"rk4"``.
      substeps: integrator sub-steps per control step (>= 1).
      dtype: ``"float32"`` or ``"float64"`` for states and params.
    """

    horizon: int = 100
    dt: float = 0.05
    integrator: str = "rk4"
    substeps: int = 1
    dtype: str = "float32"

    def validate(self) -> None:
        check_int("horizon", self.horizon, 1)
        check_float("dt", self.dt, 0.0)  # a number (a list or a string would reach the integrator)
        check_integrator(self.integrator, self.substeps, self.dt)
        resolve_dtype(self.dtype)

    @property
    def jnp_dtype(self) -> DTypeLike:
        return resolve_dtype(self.dtype)


@pytree_dataclass
class TaskState:
    """State of an analytic task: ``x`` (S,), ``context`` (C,), ``t`` () int32."""

    x: jax.Array
    context: jax.Array
    t: jax.Array


class TaskBase:
    """What every task implementation shares (analytic tasks here, MJX tasks in
    :mod:`mpjax.sim`): the :class:`~mpjax.types.TaskSpec` from its sizes, and the trace-time
    check of an action.

    A subclass provides ``name``, ``backend``, ``state_dim``, ``obs_dim``, ``action_dim``,
    ``context_dim``, ``dt`` and a ``config`` with ``horizon``.
    """

    backend: ClassVar[str] = "analytic"
    action_size_note: ClassVar[str] = ""  # what A is, for the error message (MJX: the model's nu)

    if TYPE_CHECKING:
        # What a subclass provides. Declared read-only, so that either a class attribute
        # (``state_dim = 4``) or a property (sizes read from a model) implements it.
        config: Any

        @property
        def name(self) -> str: ...
        @property
        def state_dim(self) -> int: ...
        @property
        def obs_dim(self) -> int: ...
        @property
        def action_dim(self) -> int: ...
        @property
        def context_dim(self) -> int: ...
        @property
        def dt(self) -> float: ...
    else:
        name = ""

    @property
    def spec(self) -> TaskSpec:
        return TaskSpec(
            name=self.name,
            state_dim=self.state_dim,
            obs_dim=self.obs_dim,
            action_dim=self.action_dim,
            context_dim=self.context_dim,
            dt=self.dt,
            horizon=self.config.horizon,
            backend=self.backend,
        )

    def check_action(self, action: Any) -> None:
        """Trace-time check of the action's shape (A,) and kind (floating point)."""
        shape = getattr(action, "shape", None)
        if shape != (self.action_dim,):
            raise ValueError(
                f"action for task {self.name!r} must have shape ({self.action_dim},){self.action_size_note}; got "
                f"{shape if shape is not None else type(action).__name__}"
            )
        if not jnp.issubdtype(action.dtype, jnp.floating):
            raise ValueError(f"action for task {self.name!r} must be floating point; got {action.dtype}")


class AnalyticTask(TaskBase):
    """Base class of the analytic tasks (subclasses are ``@pytree_dataclass``es).

    Subclasses set ``name``, ``state_dim``, ``action_dim``, ``context_dim`` (class attributes
    or properties), declare ``config: <Config> = static_field()`` and ``params: <Params>``,
    and implement :meth:`initial`, :meth:`transition` and optionally :meth:`observe_x`,
    :meth:`terminal_reward`, :meth:`validate_params`. Their ``params`` must carry
    ``action_low`` and ``action_high`` arrays of shape (A,).
    """

    config: Any
    params: Any

    # -- sizes ------------------------------------------------------------------------
    state_dim: ClassVar[int]
    action_dim: ClassVar[int]
    context_dim: ClassVar[int] = 0

    @property
    def obs_dim(self) -> int:
        return self.state_dim + self.context_dim

    @property
    def dt(self) -> float:
        return self.config.dt

    @property
    def dtype(self) -> DTypeLike:
        return self.config.jnp_dtype

    @property
    def action_low(self) -> jax.Array:
        return self.params.action_low

    @property
    def action_high(self) -> jax.Array:
        return self.params.action_high

    # -- the protocol -----------------------------------------------------------------
    def reset(self, key: Key) -> TaskState:
        """Draw an initial state from the task's initial-state / context distribution."""
        x, context = self.initial(key)
        return TaskState(x=x, context=context, t=jnp.zeros((), jnp.int32))

    def step(self, key: Key, state: TaskState, action: jax.Array) -> tuple[TaskState, jax.Array, jax.Array]:
        """Advance one control step.

        Args:
          key: PRNG key for control noise.
          state: the current :class:`TaskState`.
          action: (A,) action; clipped to the bounds.

        Returns:
          ``(next_state, reward (), terminated () bool)``.
        """
        self.check_action(action)
        u = jnp.clip(action.astype(self.dtype), self.action_low, self.action_high)
        x_next, reward, terminated = self.transition(key, state, u)
        next_state = TaskState(x=x_next, context=state.context, t=state.t + 1)
        return next_state, jnp.asarray(reward, self.dtype), jnp.asarray(terminated, bool)

    def observe(self, state: TaskState) -> jax.Array:
        """(O,) observation: the task's view of ``x`` followed by the context."""
        return jnp.concatenate([self.observe_x(state.x), state.context])

    def terminal_reward(self, end: EpisodeEnd) -> jax.Array:
        """Episode-level reward term (), 0 unless the task defines one."""
        return jnp.zeros((), self.dtype)

    # -- hooks for subclasses ---------------------------------------------------------
    def initial(self, key: Key) -> tuple[jax.Array, jax.Array]:
        """Return ``(x0 (S,), context (C,))``."""
        raise NotImplementedError

    def transition(self, key: Key, state: TaskState, u: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
        """Return ``(x_next (S,), reward (), terminated ())`` for the clipped action u.

        The default composes the hooks below, which another physics backend (MJX) reuses:
        ``applied_control`` (noise, saturation) → integrate ``derivative`` over dt →
        ``constrain`` (e.g. velocity limits) → ``outcome`` (reward and termination).
        """
        x_next = self.constrain(self.advance(self.derivative, state.x, self.applied_control(key, u)))
        reward, terminated = self.outcome(state, u, x_next)
        return x_next, reward, terminated

    def derivative(self, x: jax.Array, u: jax.Array) -> jax.Array:
        """ẋ (S,) of the continuous-time model for the applied control u (A,)."""
        raise NotImplementedError

    def applied_control(self, key: Key, u: jax.Array) -> jax.Array:
        """What reaches the plant for the clipped action u: control noise, saturation."""
        return u

    def constrain(self, x: jax.Array) -> jax.Array:
        """State limits applied after each control step (identity unless the task has them)."""
        return x

    def outcome(self, state: TaskState, u: jax.Array, x_next: jax.Array) -> tuple[jax.Array, jax.Array]:
        """``(reward (), terminated () bool)`` of the step state → x_next under action u."""
        raise NotImplementedError

    def observe_x(self, x: jax.Array) -> jax.Array:
        return x

    def validate_params(self) -> None:
        """Raise ``ValueError`` for inconsistent params (called by :func:`build_task`)."""

    # -- helpers ----------------------------------------------------------------------
    def advance(self, derivative: Callable[[jax.Array, jax.Array], jax.Array], x: jax.Array, u: jax.Array) -> jax.Array:
        """Integrate ẋ = derivative(x, u) over one control step with the config's integrator."""
        cfg = self.config
        return integrate(derivative, x, u, cfg.dt, cfg.integrator, cfg.substeps)

    def zeros_context(self) -> jax.Array:
        return jnp.zeros((self.context_dim,), self.dtype)


def check_bounds(name: str, low: jax.typing.ArrayLike, high: jax.typing.ArrayLike) -> None:
    """``ValueError`` unless low < high elementwise (both named in the message)."""
    low_np, high_np = np.asarray(low), np.asarray(high)
    if low_np.shape != high_np.shape:
        raise ValueError(f"{name}: low shape {low_np.shape} != high shape {high_np.shape}")
    if np.any(~(low_np < high_np)):
        raise ValueError(f"{name}: low={low_np.tolist()} must be < high={high_np.tolist()} elementwise")


# ---------------------------------------------------------------------------------------
# Building tasks from defaults plus overrides


@dataclasses.dataclass(frozen=True)
class TaskEntry:
    """What the registry stores for a task name."""

    name: str
    task_cls: type
    config_cls: type
    default_params: Callable[[Any], Any]
    description: str
    config_defaults: dict[str, Any] = dataclasses.field(default_factory=dict)

    def default_config(self) -> Any:
        """The task's static seed constants (horizon, dt, integrator, switches)."""
        return self.config_cls(**self.config_defaults)

    def build(self, **overrides: Any) -> Any:
        return build_task(self, overrides)

    def constants(self, **overrides: Any) -> dict[str, Any]:
        """Every constant of the built task: ``{"config": {...}, "params": {dotted name: value}}``."""
        task = self.build(**overrides)
        return {"config": dataclasses.asdict(task.config), "params": _flatten_params(task.params)}


def _flatten_params(params: Any, prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for name in field_names(params):
        value = getattr(params, name)
        if dataclasses.is_dataclass(value):
            out.update(_flatten_params(value, f"{prefix}{name}."))
        else:
            out[prefix + name] = np.asarray(value).tolist()
    return out


def _override_params(params: Any, key: str, value: Any, dtype: DTypeLike, path: str) -> PyTree:
    head, _, rest = key.partition(".")
    valid = field_names(params) if dataclasses.is_dataclass(params) else ()
    if head not in valid:
        raise ValueError(f"unknown parameter {path!r}; valid here: {', '.join(valid)}")
    current = getattr(params, head)
    if rest:
        return dataclasses.replace(params, **{head: _override_params(current, rest, value, dtype, path)})
    floating = jnp.issubdtype(jnp.asarray(current).dtype, jnp.floating)
    try:
        given = np.asarray(value, dtype=np.float64 if floating else None)
        if np.asarray(value).dtype.kind not in "iuf" and not (np.asarray(value).dtype.kind == "b" and not floating):
            raise TypeError(given.dtype)  # strings, objects, or True/False for a number
        new = jnp.asarray(given, dtype if floating else jnp.asarray(current).dtype)
    except (TypeError, ValueError, OverflowError):
        raise ValueError(f"parameter {path}={value!r} must be a number or a (nested) list of numbers") from None
    # a non-finite weight, mass or bound where the seed's value is finite would turn every
    # return into NaN; a parameter whose default holds ±inf (an open bound) may take one
    if floating and np.all(np.isfinite(np.asarray(current))) and not np.all(np.isfinite(given)):
        raise ValueError(f"parameter {path}={value!r} must be finite")
    if new.shape != jnp.shape(current):
        new = jnp.broadcast_to(new, jnp.shape(current)) if new.ndim == 0 else new
    if new.shape != jnp.shape(current):
        raise ValueError(f"parameter {path!r} must have shape {jnp.shape(current)}; got {new.shape}")
    return dataclasses.replace(params, **{head: new})


def build_task(entry: TaskEntry, overrides: dict[str, Any]) -> Any:
    """Build ``entry``'s task with config and parameter overrides.

    Keys naming a config field (``horizon``, ``dt``, ``integrator``, ``dtype``, task
    switches) change the static config; other keys name (possibly nested, dotted)
    parameter fields (``c2``, ``chain.mass``) and are cast to the task's dtype.

    Raises:
      ValueError: unknown keys, wrong shapes, invalid values or bounds.
    """
    config_fields = set(field_names(entry.config_cls))
    config_over = {k: v for k, v in overrides.items() if k in config_fields}
    param_over = {k: v for k, v in overrides.items() if k not in config_fields}
    config = dataclasses.replace(entry.default_config(), **config_over)
    config.validate()
    params = entry.default_params(config)
    for key, value in param_over.items():
        try:
            params = _override_params(params, key, value, config.jnp_dtype, key)
        except ValueError as err:
            fields = f". Config fields: {', '.join(sorted(config_fields))}" if str(err).startswith("unknown") else ""
            raise ValueError(f"task {entry.name!r}: {err}{fields}") from None
    task = entry.task_cls(config=config, params=params)
    check_bounds(f"task {entry.name!r} action bounds", task.action_low, task.action_high)
    task.validate_params()
    return task


__all__ = [
    "DTYPES",
    "AnalyticTask",
    "TaskBase",
    "TaskConfig",
    "TaskEntry",
    "TaskState",
    "build_task",
    "check_bounds",
    "resolve_dtype",
]
