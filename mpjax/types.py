"""Shared types and records of mpjax.

Notation: ``B`` episodes (batch), ``T`` time steps, ``S`` state size, ``O`` observation
size, ``A`` action size, ``C`` context (situation) size.

* :data:`Key` -- a JAX PRNG key (typed ``jax.random.key`` or raw ``uint32[2]``).
* :data:`Metrics` -- a flat dict of arrays; what every ``step``/``tell`` returns besides
  its state.
* :class:`TaskSpec` -- the static description of a task (sizes, dt, horizon, backend).
* :class:`Task` -- the protocol every task implements (analytic or MJX).
* :class:`EpisodeEnd` -- what a task's terminal reward sees at the end of an episode.
* :class:`Trajectory` -- the record of one (or, batched, many) episode(s).

Sign convention (project wide): tasks return **rewards** (higher is better). Where the
texts give a cost C (thesis Ch. 8 eq. 8.6) the task's return is exactly ``-C``; learners
that minimise costs use ``cost = -return``.
"""

from __future__ import annotations

from typing import Any, Protocol, TypeAlias, runtime_checkable

import jax

from mpjax._struct import config_dataclass, pytree_dataclass, static_field

Array: TypeAlias = jax.Array
Key: TypeAlias = jax.Array
PyTree: TypeAlias = Any
Metrics: TypeAlias = dict[str, jax.Array]


@config_dataclass
class TaskSpec:
    """Static facts about a task.

    Attributes:
      name: registry name, e.g. ``"pendulum-swingup"``.
      state_dim: size S of the physical state vector ``state.x``.
      obs_dim: size O of ``task.observe(state)``.
      action_dim: size A of an action.
      context_dim: size C of the situation variables sampled at reset (0 if none).
      dt: control time step in seconds.
      horizon: number of control steps of an episode.
      backend: ``"analytic"`` or ``"mjx"``.
    """

    name: str
    state_dim: int
    obs_dim: int
    action_dim: int
    context_dim: int
    dt: float
    horizon: int
    backend: str = "analytic"


@pytree_dataclass
class EpisodeEnd:
    """The end of one episode, as seen by ``Task.terminal_reward``.

    Both states are the task's ``record_state`` snapshots where it defines one (MJX tasks:
    [qpos, qvel], context and t instead of the whole ``mjx.Data``).

    Attributes:
      final_state: state after the last executed step (frozen at termination).
      last_valid_state: the last state before termination; equals ``final_state`` when the
        episode ran to the horizon.
      length: () int32, number of executed steps.
      terminated: () bool, whether the task's termination condition fired.
    """

    final_state: PyTree
    last_valid_state: PyTree
    length: Array
    terminated: Array


@runtime_checkable
class Task(Protocol):
    """What the rollout engine needs from a task. States are arbitrary pytrees."""

    @property
    def spec(self) -> TaskSpec: ...  # read-only: tasks provide it as a property or a field

    @property
    def action_low(self) -> Array: ...  # (A,)

    @property
    def action_high(self) -> Array: ...  # (A,)

    def reset(self, key: Key) -> PyTree: ...

    def step(self, key: Key, state: PyTree, action: Array) -> tuple[PyTree, Array, Array]:
        """Returns ``(next_state, reward (), terminated () bool)``."""
        ...

    def observe(self, state: PyTree) -> Array: ...  # (O,)

    def terminal_reward(self, end: EpisodeEnd) -> Array: ...  # ()

    # Optional: ``record_state(state) -> compact state`` — what trajectories and EpisodeEnd
    # keep of a (large) state; the rollout engine uses it when present.


@pytree_dataclass
class Trajectory:
    """Record of one episode; batched rollouts add a leading ``B`` axis to every leaf.

    Time-indexed fields are ``None`` when the rollout was asked for ``record="summary"``.

    Attributes:
      states: (T, ...) pytree, the state *before* step t.
      observations: (T, O) what the policy saw at step t.
      actions: (T, A) the action applied at step t (after clipping to the bounds).
      rewards: (T,) reward of step t; 0 once the episode has ended.
      dones: (T,) bool, True if the episode has ended at or before step t.
      extras: dict of (T, ...) arrays the policy returned (e.g. exploration noise).
      episode_return: () sum of rewards plus the terminal reward; ``-inf`` if non-finite
        values occurred (so that learners rank such episodes worst).
      terminal_reward: () the task's episode-level reward term.
      length: () int32, executed steps; ``length * dt`` is the fall time of a fall.
      terminated: () bool, the task's termination condition fired (e.g. a fall).
      nonfinite: () bool, the dynamics or the reward produced NaN/inf; the episode was
        ended at the last finite state.
      final_state: pytree, state after the last executed step.
      policy_state: pytree, a stateful policy's state after the last step (frozen from the
        episode's end on, or as its ``observe`` hook keeps it; :mod:`mpjax.rollout`), e.g. an
        SMDP executor's segment records; None for a plain policy.
    """

    states: PyTree | None
    observations: Array | None
    actions: Array | None
    rewards: Array | None
    dones: Array | None
    extras: dict[str, Array]
    episode_return: Array
    terminal_reward: Array
    length: Array
    terminated: Array
    nonfinite: Array
    final_state: PyTree
    policy_state: PyTree = None


__all__ = [
    "Array",
    "EpisodeEnd",
    "Key",
    "Metrics",
    "PyTree",
    "Task",
    "TaskSpec",
    "Trajectory",
    "config_dataclass",
    "pytree_dataclass",
    "static_field",
]
