"""Episodic rollout engine: a loop over time, ``vmap`` over episodes, sharded batches.

Notation: B episodes, T steps (the task's horizon unless given), O observation size,
A action size, C steps per chunk of the early-exit loop.

A **policy** is either

* a pure function ``policy(params, observation (O,), t () int32, key) -> action (A,)`` or
  ``-> (action, extras)`` with ``extras`` a dict of arrays to record (e.g. exploration noise
  ε_t for step-based policy search), or
* a **stateful policy** (:class:`StatefulPolicy`: any object with ``init`` and ``act``) for
  controllers with internal state — an SMDP motion-template executor, a tracked DMP, a
  reactive controller:

      init(key, params, observation (O,)) -> policy_state
      act(params, policy_state, observation (O,), t () int32, key)
          -> (action (A,), policy_state, extras: dict)

  and, optionally (each one the engine finds is used; without them a stateful policy is
  exactly the two methods above):

      observe(params, policy_state, transition: Transition) -> policy_state
      stop(params, policy_state) -> () bool

  The engine carries ``policy_state`` through the episode. Without ``observe``, the state
  ``act`` returns is kept only when the step ran and was finite: a non-finite step keeps
  the old state, like the task's, and the state is frozen once the episode has ended.
  With ``observe``, the policy owns its state update: at every step (also those after the
  end) the engine passes the state ``act`` returned and the step's :class:`Transition` (the
  masked reward, the next observation and snapshot, the ``active`` / ``finite`` /
  ``terminated`` / ``done`` flags) to ``observe`` and keeps what it returns, so the policy
  decides what a non-finite or unexecuted step means to it; one that masks its updates
  by ``active`` (and leaves its state alone in ``act`` once ``done`` was seen) is frozen
  after the end. An SMDP executor accumulates segment rewards and writes segment records
  there (:mod:`mpjax.primitives.smdp`).
  ``stop`` lets the policy end the episode: it is asked about the state ``act`` returned —
  True ends the episode *before* step t (the step does not run: no reward, the length does
  not count it, the task state is kept) — and, with ``observe``, about the state
  ``observe`` returned — True ends the episode *after* step t (it ran and counts). Neither
  sets ``terminated`` (the task's termination) nor ``nonfinite``.

Argument order: the engine's entry points take the key first, as everything in mpjax that
samples does (``rollout(key, task, policy, params)``, ``rollout_batch(keys, task, policy,
params)``). The policy protocol keeps brax's and gymnasium's order, key last
(``policy(params, obs, t, key)``, ``act(params, policy_state, obs, t, key)``), so that a plain
``(params, obs)``-style controller reads naturally and existing brax policies fit.

Either kind must be hashable and stable (a module-level function or a frozen dataclass
instance, not a fresh lambda per call) because it is a static argument of the compiled
rollout. At the end, ``Trajectory.policy_state`` is the stateful policy's final state
(None for a plain policy), e.g. an executor's segment records.

Semantics of one step t (per episode):

1. o_t = task.observe(s_t); a_t = policy(θ, o_t, t, k_t^π); the recorded action is a_t
   clipped to the task's bounds.
2. (s', r_t, terminated) = task.step(k_t^env, s_t, a_t).
3. **Done masking** (this is the only place in mpjax that implements it): once an episode
   has ended, its state is frozen, its rewards are 0 and its length stops counting. An
   episode ends when the task's termination fires (s' is kept as the final state; s_t is
   the last valid state), when s' or r_t is non-finite (s_t is kept; the episode is
   flagged ``nonfinite`` and its return is −inf, so a learner ranks it worst instead of
   being poisoned by NaN), or when a stateful policy's ``stop`` says so.
4. After T steps, ``task.terminal_reward(EpisodeEnd(...))`` is added to the return.

**Early exit** (``early_exit=True``, the default): the loop over time is a
``lax.while_loop`` over chunks of about C = ``chunk_steps`` steps (:data:`CHUNK_STEPS`,
adjusted to T by :func:`check_early_exit`), each a ``lax.scan`` of the same step, that stops
as soon as every episode of the batch has ended — one check per chunk, over the whole batch
(under sharding an all-reduce, so every device runs the same number of chunks). A batch of
falling episodes then costs its longest episode, rounded up to a chunk, instead of T steps;
one whose episodes run to the horizon costs the check. After the exit nothing would change
but the per-step records of ``record="full"``: they are preallocated to T and the skipped
steps are filled as the masked steps would have filled them — the frozen state and its
observation, reward 0, done, and the action and extras the policy gives at those steps (the
policy is still evaluated there, the task is not stepped). The Trajectory is that of the plain
``lax.scan`` over T steps (``early_exit=False``), bit for bit: the steps that run are the
same compiled step, and the padding actions are recomputed from the same inputs (the tests
check the bits). The scan is kept (i) for a stateful policy with ``observe``: the engine
promises it every step, also those after the end, and their :class:`Transition` needs the
task's step; (ii) where C ≥ T; (iii) on request: a ``while_loop`` cannot be differentiated in
reverse mode, so differentiate through a rollout with ``early_exit=False``.

Keys: the episode key is split into a reset key and a run key; step t uses
``fold_in(run_key, t)`` split into policy and environment keys (a stateful policy's ``init``
gets ``fold_in(run_key, 2³¹ − 1)``, which no step uses), so an episode's random
numbers do not depend on batching or sharding (its floats agree to rounding: XLA:CPU may
vectorise sin/cos differently for another per-device batch size). Batched rollouts vmap the
step **inside** the loop body (the CPU rule of DESIGN.md: few, large ops per step), and
shard the episode axis over all local devices (``mesh``; :mod:`mpjax.sharding` pads and places
it; a Mesh given explicitly is a sharding constraint also when the rollout is traced inside a
learner's ``jit``, where the default ``"auto"`` keeps the caller's placement).

**Host-driven rollouts** (:func:`rollout_host`): a policy that cannot be traced (a
scikit-learn regressor) is run by a Python loop over t that calls the engine's own jitted,
vmapped masked step with the host's actions — the same semantics, keys and
:class:`~mpjax.types.Trajectory` as :func:`rollout_batch`.

References: brax's ``training/acting.py`` and env wrappers (behaviour layered over one
``step``) are the model of the hooks.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from functools import partial
from typing import Any, Literal, Protocol, TypeGuard, cast, runtime_checkable

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh

from mpjax import sharding
from mpjax._struct import pytree_dataclass
from mpjax.types import EpisodeEnd, Key, Metrics, PyTree, Task, Trajectory

Record = Literal["full", "summary"]
RECORDS = ("full", "summary")
EPISODE_AXIS = "episodes"
# Steps between two "all ended?" checks of the early-exit loop: a fallen batch runs up to a
# chunk past its longest episode, and each chunk costs one reduction over the batch (an
# all-reduce when sharded; on a GPU a copy of the flag to the host) and one loop iteration.
# CPU, balance-4link, B = 20000 random episodes (longest 58 of 500 steps): chunks of 4, 5 and
# 10 (16 → 10 at T = 500) ran 60 steps in the same time, 25 ran 75 and took 30 % longer; on a
# task that never terminates no chunk length costs measurably more than the scan.
CHUNK_STEPS = 16
_INIT_FOLD = 2**31 - 1  # fold_in data of a stateful policy's init key (steps use 0 … T−1)


@runtime_checkable
class StatefulPolicy(Protocol):
    """A policy with internal state that the rollout engine carries (module docstring).

    ``observe`` and ``stop`` are optional: the engine uses them where the policy defines them
    (:func:`has_observe`, :func:`has_stop`).
    """

    def init(self, key: Key, params: PyTree, observation: jax.Array) -> PyTree: ...

    def act(
        self, params: PyTree, policy_state: PyTree, observation: jax.Array, t: jax.Array, key: Key
    ) -> tuple[jax.Array, PyTree, dict]: ...


@pytree_dataclass
class Transition:
    """What a stateful policy's ``observe`` sees after step t of one episode.

    Attributes:
      t: () int32, the step.
      observation: (O,) o_t, what ``act`` saw.
      state: snapshot (:func:`snapshot`) of s_t, the state the step started from.
      action: (A,) a_t as applied (clipped to the task's bounds).
      reward: () r_t, 0 unless the step ran and was finite.
      next_observation: (O,) the observation of the state the episode continues from: s_{t+1},
        or s_t again where the step was non-finite or did not run.
      next_state: snapshot of that state.
      active: () bool, the step ran (the episode had not ended and ``stop`` did not end it
        before the step).
      finite: () bool, s_{t+1} and r_t are finite.
      terminated: () bool, the task's termination fired at this step (it ran and was finite).
      done: () bool, the episode has ended at or before this step (by termination, a
        non-finite value or the policy's ``stop`` before the step).
    """

    t: jax.Array
    observation: jax.Array
    state: PyTree
    action: jax.Array
    reward: jax.Array
    next_observation: jax.Array
    next_state: PyTree
    active: jax.Array
    finite: jax.Array
    terminated: jax.Array
    done: jax.Array


Policy = Callable[..., Any] | StatefulPolicy


class _Observes(Protocol):
    """A stateful policy with the optional ``observe`` hook (module docstring)."""

    def observe(self, params: PyTree, policy_state: PyTree, transition: Transition) -> PyTree: ...


class _Stops(Protocol):
    """A stateful policy with the optional ``stop`` hook (module docstring)."""

    def stop(self, params: PyTree, policy_state: PyTree) -> jax.Array: ...


@pytree_dataclass
class _Carry:
    state: PyTree
    last_valid: PyTree  # None where the task's terminal reward does not read it (_reads_last_valid)
    done: jax.Array
    terminated: jax.Array
    nonfinite: jax.Array
    length: jax.Array
    total: jax.Array
    key: jax.Array
    policy_state: PyTree = None  # a stateful policy's state; None for a plain policy


def is_stateful(policy: Any) -> TypeGuard[StatefulPolicy]:
    """Whether ``policy`` is a :class:`StatefulPolicy` (has ``init`` and ``act``)."""
    return isinstance(policy, StatefulPolicy)


def has_observe(policy: Any) -> TypeGuard[_Observes]:
    """Whether ``policy`` is stateful and defines the optional ``observe`` hook."""
    return is_stateful(policy) and callable(getattr(policy, "observe", None))


def has_stop(policy: Any) -> TypeGuard[_Stops]:
    """Whether ``policy`` is stateful and defines the optional ``stop`` hook."""
    return is_stateful(policy) and callable(getattr(policy, "stop", None))


def tree_where(cond: jax.Array, a: PyTree, b: PyTree) -> PyTree:
    """Leafwise ``where(cond, a, b)`` of two pytrees of the same structure (cond a () bool)."""
    return jax.tree.map(lambda x, y: jnp.where(cond, x, y), a, b)


def all_finite(tree: PyTree) -> jax.Array:
    """() bool: every floating-point leaf of ``tree`` is finite (integer leaves are ignored)."""
    leaves = [jnp.all(jnp.isfinite(x)) for x in jax.tree.leaves(tree) if jnp.issubdtype(x.dtype, jnp.inexact)]
    return jnp.all(jnp.stack(leaves)) if leaves else jnp.ones((), bool)


def _split_policy_output(out: Any, action_dim: int, name: str) -> tuple[jax.Array, dict]:
    if isinstance(out, tuple):
        if len(out) != 2 or not isinstance(out[1], dict):
            raise ValueError(f"policy must return an action or (action, extras: dict); got a tuple of {len(out)}")
        action, extras = out
    else:
        action, extras = out, {}
    shape = getattr(action, "shape", None)
    if shape != (action_dim,):
        raise ValueError(f"policy action for task {name!r} must have shape ({action_dim},); got {shape}")
    return action, extras


def snapshot(task: Task, state: PyTree) -> PyTree:
    """What the engine keeps of a state besides the live one: ``task.record_state(state)``
    (e.g. [qpos, qvel] of an ``mjx.Data``) where the task defines it, else the state."""
    return task.record_state(state) if hasattr(task, "record_state") else state


def _reads_last_valid(task: Task, end: EpisodeEnd) -> bool:
    """Whether ``task.terminal_reward`` reads ``end.last_valid_state`` (its jaxpr uses it).

    Where it does not, the engine carries no last valid state: XLA drops such a dead loop
    variable from a ``lax.scan``, but not from the early-exit loop's scan nested in a while
    loop, where updating it every step made the early exit ~15 % slower than the scan on
    pendulum-swingup (a cheap step whose terminal reward ignores it).
    """
    terminal = lambda last_valid: task.terminal_reward(dataclasses.replace(end, last_valid_state=last_valid))  # noqa: E731
    jaxpr = jax.make_jaxpr(terminal)(end.last_valid_state).jaxpr
    inputs = {id(v) for v in jaxpr.invars}
    return any(id(v) in inputs for eqn in jaxpr.eqns for v in eqn.invars) or any(id(v) in inputs for v in jaxpr.outvars)


def _init_carry(task: Task, policy: Policy | None, params: PyTree, key: Key) -> _Carry:
    reset_key, run_key = _episode_split(key)
    state = task.reset(reset_key)
    dtype = task.action_low.dtype
    false = jnp.zeros((), bool)
    policy_state = None
    if is_stateful(policy):
        policy_state = policy.init(jax.random.fold_in(run_key, _INIT_FOLD), params, task.observe(state))
    first = snapshot(task, state)
    length = jnp.zeros((), jnp.int32)
    reads = _reads_last_valid(
        task, EpisodeEnd(final_state=first, last_valid_state=first, length=length, terminated=false)
    )
    return _Carry(
        state=state,
        last_valid=first if reads else None,
        done=false,
        terminated=false,
        nonfinite=false,
        length=length,
        total=jnp.zeros((), dtype),
        key=run_key,
        policy_state=policy_state,
    )


def _act(policy: Policy, params: PyTree, carry: _Carry, obs: jax.Array, t: jax.Array, key: Key, task: Task):
    """(action, next policy state, extras) of either kind of policy."""
    if is_stateful(policy):
        out = policy.act(params, carry.policy_state, obs, t, key)
        if not (isinstance(out, tuple) and len(out) == 3 and isinstance(out[2], dict)):
            raise ValueError("a stateful policy's act must return (action, policy_state, extras: dict)")
        action, policy_state, extras = out
        action, _ = _split_policy_output(action, task.spec.action_dim, task.spec.name)
        return action, policy_state, extras
    plain = cast(Callable[..., Any], policy)
    action, extras = _split_policy_output(plain(params, obs, t, key), task.spec.action_dim, task.spec.name)
    return action, None, extras


def _stop(policy: Any, params: PyTree, policy_state: PyTree) -> jax.Array | None:
    """() bool of the policy's ``stop`` hook, or None where it has none."""
    if not has_stop(policy):
        return None
    stop = jnp.asarray(cast(_Stops, policy).stop(params, policy_state))
    if stop.shape != () or stop.dtype != jnp.bool_:
        raise ValueError(f"a stateful policy's stop must return a () bool; got shape {stop.shape}, {stop.dtype}")
    return stop


def _episode_split(key: Key) -> tuple[Key, Key]:
    """(reset key, run key) of the episode with key ``key``: the run key seeds every step."""
    reset_key, run_key = jax.random.split(key)
    return reset_key, run_key


def _step_keys_of(run_key: Key, t: jax.Array) -> tuple[Key, Key]:
    """(policy key, environment key) of step t: ``fold_in(run_key, t)`` split in two."""
    policy_key, env_key = jax.random.split(jax.random.fold_in(run_key, t))
    return policy_key, env_key


def _step_keys(carry: _Carry, t: jax.Array) -> tuple[Key, Key]:
    return _step_keys_of(carry.key, t)


def environment_keys(key: Key, n_steps: int) -> jax.Array:
    """(T, …) the keys the engine passes to ``task.step`` at t = 0 … T−1 of the episode with key ``key``.

    ``key`` is one episode's key as :func:`rollout_batch` receives it (one of
    :func:`episode_keys`). A full record's ``actions`` are the clipped actions the policy gave;
    what reached the plant can differ (a task's control noise and saturation,
    ``task.applied_control(key, u)``): ``task.applied_control(environment_keys(key, T)[t],
    actions[t])`` recomputes it exactly — e.g. to learn a dynamics model on the torques that
    moved the system (:mod:`tasks.experiments.pmp_balance4`).
    """
    if isinstance(n_steps, bool) or not isinstance(n_steps, int | np.integer) or n_steps < 1:
        raise ValueError(f"n_steps={n_steps!r} must be an integer >= 1")
    run_key = _episode_split(key)[1]
    return jax.vmap(lambda t: _step_keys_of(run_key, t)[1])(jnp.arange(int(n_steps)))


@pytree_dataclass
class _Outcome:
    """The flags of one masked step (per episode), besides the new carry."""

    action: jax.Array  # (A,) as applied
    reward: jax.Array  # () masked
    active: jax.Array  # () bool, the step ran
    finite: jax.Array  # () bool
    terminated: jax.Array  # () bool, the task's termination fired (active & finite)


def _applied(task: Task, done: jax.Array, action: jax.Array) -> jax.Array:
    """(A,) the action as applied and recorded: clipped to the task's bounds, in its dtype."""
    # an ended episode's step is computed and thrown away; a non-finite action there (from a policy
    # that went NaN) would make it NaN again at every step, which costs a vmapped batch dearly
    # (MJX's solver runs to its iteration limit in every lane while one lane does not converge)
    action = jnp.where(done & ~jnp.isfinite(action), jnp.zeros_like(action), action)
    return jnp.clip(action, task.action_low, task.action_high).astype(task.action_low.dtype)


def _advance(
    task: Task, carry: _Carry, action: jax.Array, env_key: Key, stop: jax.Array | None
) -> tuple[_Carry, _Outcome]:
    """THE done / non-finite masking of one step of one episode (module docstring, step 3).

    ``stop`` (() bool or None): the policy ends the episode before this step. Returns (carry
    with the task's part updated — the policy state is the caller's — and an :class:`_Outcome`).
    """
    action = _applied(task, carry.done, action)
    next_state, reward, terminated = task.step(env_key, carry.state, action)

    # Non-finite values anywhere in the physics reach the snapshot's state variables within a
    # step, so checking the snapshot suffices (one reduction instead of one per mjx.Data field).
    next_snapshot = snapshot(task, next_state)
    finite = all_finite(next_snapshot) & jnp.isfinite(reward)
    active = ~carry.done if stop is None else ~carry.done & ~stop
    ends_bad = active & ~finite
    ends_ok = active & finite & terminated
    keep_old = ~active | ~finite
    reward = jnp.where(active & finite, reward, jnp.zeros_like(reward))
    done = carry.done | ends_ok | ends_bad
    new = dataclasses.replace(
        carry,
        state=tree_where(keep_old, carry.state, next_state),
        last_valid=None
        if carry.last_valid is None
        else tree_where(active & finite & ~terminated, next_snapshot, carry.last_valid),
        done=done if stop is None else done | stop,
        terminated=carry.terminated | ends_ok,
        nonfinite=carry.nonfinite | ends_bad,
        length=carry.length + active.astype(jnp.int32),
        total=carry.total + reward,
    )
    return new, _Outcome(action=action, reward=reward, active=active, finite=finite, terminated=ends_ok)


def _step(task: Task, policy: Policy, params: PyTree, record: str, carry: _Carry, t: jax.Array):
    """One masked step of one episode. Returns (carry, per-step record or None)."""
    policy_key, env_key = _step_keys(carry, t)
    obs = task.observe(carry.state)
    action, policy_state, extras = _act(policy, params, carry, obs, t, policy_key, task)
    new, out = _advance(task, carry, action, env_key, _stop(policy, params, policy_state))
    if has_observe(policy):
        transition = Transition(
            t=t,
            observation=obs,
            state=snapshot(task, carry.state),
            action=out.action,
            reward=out.reward,
            next_observation=task.observe(new.state),
            next_state=snapshot(task, new.state),
            active=out.active,
            finite=out.finite,
            terminated=out.terminated,
            done=new.done,
        )
        # observe owns the state update (no engine masking): it sees every step, also those
        # after the end (active False), and keeps its state where it masks its updates by active
        policy_state = policy.observe(params, policy_state, transition)
        stop_after = _stop(policy, params, policy_state)
        if stop_after is not None:
            new = dataclasses.replace(new, done=new.done | stop_after)
    elif policy_state is not None:
        keep_old = ~out.active | ~out.finite
        policy_state = tree_where(keep_old, carry.policy_state, policy_state)
    new = dataclasses.replace(new, policy_state=policy_state)
    return new, None if record == "summary" else _record(task, carry, obs, new, out, extras)


def _record(task: Task, carry: _Carry, obs: jax.Array, new: _Carry, out: _Outcome, extras: dict) -> dict:
    """The per-step fields of a ``record="full"`` trajectory (before stacking over time)."""
    return dict(
        states=snapshot(task, carry.state),
        observations=obs,
        actions=out.action,
        rewards=out.reward,
        dones=new.done,
        extras=extras,
    )


def _idle_record(task: Task, policy: Policy, params: PyTree, carry: _Carry, t: jax.Array) -> dict:
    """The per-step fields of step t of an ended episode (``carry.done``), without stepping the task.

    What :func:`_step` records there: the frozen state and its observation, done, and the
    action and extras the policy gives at t (it is asked with the frozen policy state, which
    ``act`` cannot change once the episode has ended). The reward, 0, is left out: the
    early-exit loop's buffers start at 0.
    """
    policy_key, _ = _step_keys(carry, t)
    obs = task.observe(carry.state)
    action, _, extras = _act(policy, params, carry, obs, t, policy_key, task)
    return dict(
        states=snapshot(task, carry.state),
        observations=obs,
        actions=_applied(task, carry.done, action),
        dones=carry.done,
        extras=extras,
    )


def _time_loop(step, idle, carry: _Carry, horizon: int, record: str, chunk: int | None):
    """Run ``step`` over t = 0 … T−1: ``lax.scan`` (``chunk`` None) or the early-exit loop.

    ``step(carry, t) -> (carry, record or None)`` and ``idle(carry, t) -> record`` (see
    :func:`_idle_record`) act on the whole batch (or one episode); records come back stacked
    over a leading time axis (T, ...), as ``lax.scan`` stacks them. The early-exit loop is a
    ``while_loop`` over ⌈T/C⌉ chunks, each a ``lax.scan`` of C = ``chunk`` steps (a static
    length: no per-step loop test, which a GPU would pay for with a copy to the host), that
    stops once ``carry.done`` is all True; with ``record="full"`` a second loop of chunks fills
    the records of the steps it skipped with ``idle`` (module docstring, Early exit). Where C
    does not divide T the last chunk's steps past T run as steps after the end and their
    records are dropped (:func:`check_early_exit` keeps them few).
    """
    times = jnp.arange(horizon, dtype=jnp.int32)
    if chunk is None:
        return jax.lax.scan(step, carry, times)
    n_chunks = -(-horizon // chunk)
    padded = n_chunks * chunk

    def masked_step(c: _Carry, t: jax.Array):
        if padded == horizon:
            return step(c, t)
        # past the horizon: an ended episode's step (nothing changes), then the real done flag back
        past = t >= horizon
        new, rec = step(dataclasses.replace(c, done=c.done | past), t)
        return dataclasses.replace(new, done=jnp.where(past, c.done, new.done)), rec

    def chunk_times(i: jax.Array) -> jax.Array:
        return i * chunk + jnp.arange(chunk, dtype=jnp.int32)

    def write(buffers: dict, recs: dict, i: jax.Array) -> dict:
        put = lambda b, x: jax.lax.dynamic_update_slice_in_dim(b, x, i * chunk, 0)  # noqa: E731
        # only recs' fields: an idle step's reward stays the buffer's 0
        return buffers | {k: jax.tree.map(put, buffers[k], v) for k, v in recs.items()}

    buffers = None
    if record == "full":
        template = jax.eval_shape(step, carry, times[0])[1]
        buffers = jax.tree.map(lambda x: jnp.zeros((padded, *x.shape), x.dtype), template)

    def running(state) -> jax.Array:
        i, c, _ = state
        return (i < n_chunks) & ~jnp.all(c.done)  # the whole batch: one reduction (all-reduce when sharded)

    def run_chunk(state):
        i, c, bufs = state
        c, recs = jax.lax.scan(masked_step, c, chunk_times(i))
        return i + 1, c, None if bufs is None else write(bufs, recs, i)

    i_exit, carry, buffers = jax.lax.while_loop(running, run_chunk, (jnp.zeros((), jnp.int32), carry, buffers))
    if record == "full":

        def idle_step(c: _Carry, t: jax.Array):
            # the barrier hides that c is loop-invariant: XLA would hoist the policy's arithmetic
            # on the frozen observation out of the loop and round it differently (no fused
            # multiply-add across the hoist) than the step, which computes it in one fusion
            c = jax.lax.optimization_barrier(c)
            return c, idle(c, t)

        def idle_chunk(state):
            i, bufs = state
            _, recs = jax.lax.scan(idle_step, carry, chunk_times(i))
            return i + 1, write(bufs, recs, i)

        _, buffers = jax.lax.while_loop(lambda state: state[0] < n_chunks, idle_chunk, (i_exit, buffers))
        buffers = jax.tree.map(lambda b: b[:horizon], buffers)
    return carry, buffers


def _finish(task: Task, carry: _Carry, steps: dict | None, time_axis: int) -> Trajectory:
    end = EpisodeEnd(
        final_state=snapshot(task, carry.state),
        # a stand-in of the same structure where the terminal reward does not read it
        last_valid_state=snapshot(task, carry.state) if carry.last_valid is None else carry.last_valid,
        length=carry.length,
        terminated=carry.terminated,
    )
    terminal = task.terminal_reward(end)
    nonfinite = carry.nonfinite | ~jnp.isfinite(terminal)
    terminal = jnp.where(jnp.isfinite(terminal), terminal, jnp.zeros_like(terminal))
    episode_return = jnp.where(nonfinite, -jnp.inf, carry.total + terminal)
    if steps is None:
        steps = dict(states=None, observations=None, actions=None, rewards=None, dones=None, extras={})
    elif time_axis != 0:
        steps = jax.tree.map(lambda x: jnp.moveaxis(x, 0, time_axis), steps)
    final_state = end.final_state
    return Trajectory(
        **steps,
        episode_return=episode_return,
        terminal_reward=terminal,
        length=carry.length,
        terminated=carry.terminated,
        nonfinite=nonfinite,
        final_state=final_state,
        policy_state=carry.policy_state,
    )


def check_rollout_args(task: Any, record: str, horizon: int | None) -> int:
    """Validate a task, record mode and horizon (``ValueError``); returns the horizon to use."""
    if not isinstance(task, Task):
        raise ValueError(f"task={task!r} does not implement the Task protocol (spec, reset, step, observe, ...)")
    if record not in RECORDS:
        raise ValueError(f"record={record!r} is not known; allowed: {', '.join(RECORDS)}")
    horizon = task.spec.horizon if horizon is None else horizon
    if not isinstance(horizon, int | np.integer) or horizon < 1:
        raise ValueError(f"horizon={horizon!r} must be an integer >= 1")
    return int(horizon)


def check_early_exit(policy: Any, early_exit: bool, chunk_steps: int, horizon: int) -> int | None:
    """Validate ``early_exit`` and ``chunk_steps`` (``ValueError``); returns the static chunk
    length of the early-exit loop, or None where the plain scan runs (module docstring).

    The chunk length is the largest divisor of T in [⌈C/2⌉, C] (T = 500, C = 16: 10), else
    ⌈T / ⌈T/C⌉⌉, whose ⌈T/C⌉ chunks overrun T by fewer than T/C steps.
    """
    if not isinstance(early_exit, bool | np.bool_):
        raise ValueError(f"early_exit={early_exit!r} must be a bool")
    if isinstance(chunk_steps, bool) or not isinstance(chunk_steps, int | np.integer) or chunk_steps < 1:
        raise ValueError(f"chunk_steps={chunk_steps!r} must be an integer >= 1")
    if not early_exit or has_observe(policy) or chunk_steps >= horizon:
        return None
    c = int(chunk_steps)
    divisors = [d for d in range(c, (c + 1) // 2 - 1, -1) if horizon % d == 0]
    return divisors[0] if divisors else -(-horizon // -(-horizon // c))


@partial(jax.jit, static_argnames=("policy", "horizon", "record", "chunk"))
def _rollout_one(task, policy, params, key, horizon, record, chunk=None):
    carry = _init_carry(task, policy, params, key)
    step = lambda c, t: _step(task, policy, params, record, c, t)  # noqa: E731
    idle = lambda c, t: _idle_record(task, policy, params, c, t)  # noqa: E731
    carry, steps = _time_loop(step, idle, carry, horizon, record, chunk)
    return _finish(task, carry, steps, time_axis=0)


@partial(jax.jit, static_argnames=("policy", "horizon", "record", "params_batched", "task_axes", "chunk"))
def _rollout_many(task, policy, params, keys, horizon, record, params_batched, task_axes=None, chunk=None):
    # task_axes: None (one task for all episodes) or the task's flattened in_axes (0 / None);
    # params_batched: a _batch_spec (hashable); chunk: check_early_exit's C, or None for the scan
    axes = None if task_axes is None else jax.tree.unflatten(jax.tree.structure(task), task_axes)
    params_axes = _params_axes(params_batched)
    init = lambda tk, p, k: _init_carry(tk, policy, p, k)  # noqa: E731
    carry = jax.vmap(init, in_axes=(axes, params_axes, 0))(task, params, keys)
    step = jax.vmap(
        lambda tk, p, c, t: _step(tk, policy, p, record, c, t),
        in_axes=(axes, params_axes, 0, None),
    )
    idle = jax.vmap(
        lambda tk, p, c, t: _idle_record(tk, policy, p, c, t),
        in_axes=(axes, params_axes, 0, None),
    )
    # vmap inside the loop body (the CPU rule of DESIGN.md); the early exit's "all done" is then
    # one reduction over the batch, not a batched predicate
    carry, steps = _time_loop(
        lambda c, t: step(task, params, c, t), lambda c, t: idle(task, params, c, t), carry, horizon, record, chunk
    )
    return jax.vmap(lambda tk, c, s: _finish(tk, c, s, time_axis=0), in_axes=(axes, 0, 1))(task, carry, steps)


def _flat_task_axes(task: Task, task_axes: Any, n: int) -> tuple | None:
    """Validate ``task_axes`` (a pytree like ``task`` with 0 / None leaves) and flatten it."""
    if task_axes is None:
        return None
    leaves = jax.tree.leaves(task_axes, is_leaf=lambda x: x is None)
    task_leaves = jax.tree.leaves(task)
    if len(leaves) != len(task_leaves) or any(a not in (0, None) for a in leaves):
        raise ValueError(
            "task_axes must mirror the task's pytree with 0 (batched over episodes) or None at every leaf; "
            "build it with e.g. MjxTask.randomized(...)"
        )
    for leaf, axis in zip(task_leaves, leaves, strict=True):
        if axis == 0 and (jnp.ndim(leaf) == 0 or leaf.shape[0] != n):
            raise ValueError(f"a batched task field has shape {jnp.shape(leaf)}; its leading axis must be B={n}")
    return tuple(leaves)


def rollout(
    key: Key,
    task: Task,
    policy: Policy,
    params: PyTree,
    *,
    horizon: int | None = None,
    record: Record = "full",
    early_exit: bool = True,
    chunk_steps: int = CHUNK_STEPS,
) -> Trajectory:
    """Roll out one episode.

    Args:
      key: PRNG key of the episode (reset, policy and control noise).
      task: a :class:`~mpjax.types.Task` (e.g. ``tasks.registry.make("pendulum-swingup")``).
      policy: ``policy(params, obs (O,), t, key) -> action (A,)`` or ``(action, extras)``, or
        a :class:`StatefulPolicy` (module docstring).
      params: the policy's parameters (any pytree).
      horizon: number of steps; the task's horizon by default.
      record: ``"full"`` (time-indexed fields) or ``"summary"`` (returns and lengths only).
      early_exit: stop the loop over time once every episode has ended (module docstring,
        Early exit; the result is the same bit for bit). False runs the plain scan over T
        steps (e.g. to differentiate through the rollout in reverse mode).
      chunk_steps: C, steps between two "all ended?" checks of the early exit
        (:data:`CHUNK_STEPS`).

    Returns:
      a :class:`~mpjax.types.Trajectory` with time-indexed fields of shape (T, ...).
    """
    horizon = check_rollout_args(task, record, horizon)
    chunk = check_early_exit(policy, early_exit, chunk_steps, horizon)
    return _rollout_one(task, policy, params, key, horizon=horizon, record=record, chunk=chunk)


def episode_keys(key: Key, n_episodes: int) -> jax.Array:
    """(B,) per-episode keys split from one key."""
    if not isinstance(n_episodes, int | np.integer) or n_episodes < 1:
        raise ValueError(f"n_episodes={n_episodes!r} must be an integer >= 1")
    return jax.random.split(key, int(n_episodes))


def default_mesh() -> Mesh | None:
    """A 1-D mesh over all local devices along ``"episodes"``, or None with a single device
    (:func:`mpjax.sharding.default_mesh`)."""
    return sharding.default_mesh(EPISODE_AXIS)


def rollout_batch(
    keys: jax.Array,
    task: Task,
    policy: Policy,
    params: PyTree,
    *,
    params_batched: bool | PyTree = False,
    horizon: int | None = None,
    record: Record = "full",
    mesh: Mesh | Literal["auto"] | None = "auto",
    task_axes: Any = None,
    early_exit: bool = True,
    chunk_steps: int = CHUNK_STEPS,
) -> Trajectory:
    """Roll out B episodes in one compiled call, sharded over the local devices.

    Args:
      keys: (B,) per-episode keys (see :func:`episode_keys`).
      task: the task (shared by all episodes; vmap over ``task.params`` for domain
        randomisation).
      policy: as in :func:`rollout`.
      params: policy parameters, shared by all episodes, or with a leading (B,) axis on
        every leaf when ``params_batched`` (one parameter vector per episode, as a
        population of a policy-search method).
      params_batched: whether ``params`` carries the episode axis: a bool, or a pytree prefix
        of ``params`` with a bool per subtree (like ``jax.vmap``'s ``in_axes``; e.g.
        ``(True, False)`` for per-episode parameters and a shared hyperparameter).
      horizon: steps per episode; the task's horizon by default.
      record: ``"full"`` or ``"summary"``.
      mesh: ``"auto"`` (all local devices along axis ``"episodes"`` when there are several;
        traced inside a caller's ``jit``, the caller's placement is kept), ``None`` (no
        sharding) or a 1-D :class:`jax.sharding.Mesh` (the episode axis constrained onto it,
        inside a ``jit`` too). B need not divide the device count: the batch is padded and the
        padding dropped.
      task_axes: domain randomisation — a pytree like ``task`` with 0 at the fields that
        carry a leading (B,) axis (one value per episode) and None elsewhere, as returned
        by :meth:`mpjax.sim.MjxTask.randomized`.
      early_exit: stop the loop over time once every episode of the batch has ended
        (module docstring, Early exit; the result is the same bit for bit). False runs the
        plain scan over T steps (e.g. to differentiate through the rollout in reverse mode).
      chunk_steps: C, steps between two "all ended?" checks of the early exit
        (:data:`CHUNK_STEPS`).

    Returns:
      a :class:`~mpjax.types.Trajectory` whose leaves have a leading (B,) axis
      (time-indexed ones are (B, T, ...)).
    """
    horizon = check_rollout_args(task, record, horizon)
    n = check_batch(params, keys, params_batched)
    flat_axes = _flat_task_axes(task, task_axes, n)
    spec = _batch_spec(params_batched)
    chunk = check_early_exit(policy, early_exit, chunk_steps, horizon)
    run = partial(
        _rollout_many,
        policy=policy,
        horizon=horizon,
        record=record,
        params_batched=spec,
        task_axes=flat_axes,
        chunk=chunk,
    )
    return _run_batch(run, task, params, keys, spec, flat_axes, mesh)


BatchSpec = bool | tuple[Any, tuple[bool, ...]]  # params_batched, hashable: a bool or (treedef, flags)


def _batch_spec(params_batched: bool | PyTree) -> BatchSpec:
    """``params_batched`` as a hashable static value: a bool, or (treedef, one bool per subtree)."""
    if isinstance(params_batched, bool | np.bool_):
        return bool(params_batched)
    flags, treedef = jax.tree.flatten(params_batched)
    if not flags or not all(isinstance(f, bool | np.bool_) for f in flags):
        raise ValueError(
            f"params_batched={params_batched!r} must be a bool or a pytree prefix of params with a bool per subtree"
        )
    return treedef, tuple(bool(f) for f in flags)


def _split_params(params: PyTree, spec: BatchSpec) -> tuple[list, tuple[bool, ...], Callable[[list], PyTree]]:
    """(subtrees of ``params``, whether each is batched, the inverse) under ``spec``."""
    if isinstance(spec, bool):
        return [params], (spec,), lambda parts: parts[0]
    treedef, flags = spec
    try:
        parts = treedef.flatten_up_to(params)
    except (ValueError, TypeError) as err:
        raise ValueError(f"params_batched={treedef.unflatten(flags)!r} is not a pytree prefix of params") from err
    return parts, flags, treedef.unflatten


def _params_axes(spec: BatchSpec) -> Any:
    """The ``in_axes`` of params under ``spec`` (0 where batched, None where shared)."""
    if isinstance(spec, bool):
        return 0 if spec else None
    treedef, flags = spec
    return treedef.unflatten([0 if f else None for f in flags])


def check_batch(params: PyTree, keys: jax.Array, params_batched: bool | PyTree) -> int:
    """Validate the episode axis of ``keys`` (B, ...) and the leading (B,) axis of every leaf of
    ``params`` that ``params_batched`` (as in :func:`rollout_batch`) batches (``ValueError``
    otherwise); returns B."""
    if getattr(keys, "ndim", 0) < 1:
        raise ValueError(f"keys must have a leading episode axis (B,); got shape {jnp.shape(keys)}")
    typed = jax.dtypes.issubdtype(keys.dtype, jax.dtypes.prng_key)
    raw_size = jax.random.key_data(jax.random.key(0)).shape[-1]  # the default key impl's uint32 words
    if not typed and (keys.dtype != jnp.uint32 or keys.ndim != 2 or keys.shape[1] != raw_size):
        raise ValueError(
            f"keys has dtype {keys.dtype} and shape {tuple(keys.shape)}; allowed: (B,) typed PRNG keys or "
            f"raw uint32 keys of shape (B, {raw_size}) (see episode_keys)"
        )
    n = keys.shape[0]
    parts, flags, _ = _split_params(params, _batch_spec(params_batched))
    if any(flags):
        batched = [leaf for part, flag in zip(parts, flags, strict=True) if flag for leaf in jax.tree.leaves(part)]
        sizes = {leaf.shape[0] if jnp.ndim(leaf) else None for leaf in batched}
        if sizes != {n}:
            raise ValueError(
                f"params_batched={params_batched!r} needs a leading axis of size B={n} on every batched leaf; "
                f"got {sizes}"
            )
    return n


def _run_batch(run, task, params, keys, params_batched: BatchSpec, flat_axes, mesh):
    """Call ``run(task, params=, keys=)`` with the episode axis padded and sharded over ``mesh``.

    ``task`` is None when the task is baked into ``run`` (see :func:`compile_rollout`).
    """
    keys = jnp.asarray(keys)
    n = keys.shape[0]
    if isinstance(mesh, str) and mesh == "auto" and sharding.traced(keys):
        # the default inside a caller's jit: keep the caller's placement. A constraint onto all
        # devices would fail where an input of the caller is committed to one device (eager GP
        # factors are), and the caller decides what its program spreads (an explicit Mesh does)
        mesh = None
    mesh = sharding.resolve_mesh(mesh, EPISODE_AXIS)
    if mesh is None:
        return run(task, params=params, keys=keys)
    pad = sharding.padding(n, mesh)
    keys = sharding.place_rows(sharding.pad_rows(keys, pad), mesh)
    parts, flags, rebuild = _split_params(params, params_batched)
    params = rebuild(
        [
            sharding.place_rows(sharding.pad_rows(part, pad), mesh) if flag else sharding.place_replicated(part, mesh)
            for part, flag in zip(parts, flags, strict=True)
        ]
    )
    if flat_axes is not None:
        leaves, treedef = jax.tree.flatten(task)
        leaves = [
            sharding.place_rows(sharding.pad_rows(x, pad), mesh) if a == 0 else x
            for x, a in zip(leaves, flat_axes, strict=True)
        ]
        task = jax.tree.unflatten(treedef, leaves)
    return sharding.drop_rows(run(task, params=params, keys=keys), n, pad)


class CompiledRollout:
    """``rollout_batch`` for one fixed task, compiled with the task's arrays as constants.

    Passing a task as an argument keeps one compiled program for every parameter value
    (and allows ``task_axes``); baking it in lets XLA fold the model into the program,
    which makes MJX rollouts ~3x faster on the CPU (see BENCHMARKS.md, ``mjx-rollout``).
    Learners that roll out the same task every iteration should build one of these once.

    Call it as ``compiled(keys, params) -> Trajectory`` (shapes as in :func:`rollout_batch`);
    the constructor's keywords are :func:`rollout_batch`'s.
    """

    def __init__(
        self,
        task: Task,
        policy: Policy,
        *,
        params_batched: bool | PyTree = False,
        horizon: int | None = None,
        record: Record = "summary",
        mesh: Mesh | Literal["auto"] | None = "auto",
        early_exit: bool = True,
        chunk_steps: int = CHUNK_STEPS,
    ):
        self.task = task
        self.horizon = check_rollout_args(task, record, horizon)
        self.params_batched = _batch_spec(params_batched)
        self.mesh = mesh
        body = partial(
            cast(Any, _rollout_many).__wrapped__,  # the function under jax.jit (its type hides it)
            task,
            policy,
            horizon=self.horizon,
            record=record,
            params_batched=self.params_batched,
            task_axes=None,
            chunk=check_early_exit(policy, early_exit, chunk_steps, self.horizon),
        )
        self._compiled = jax.jit(lambda params, keys: body(params, keys))

    def __call__(self, keys: jax.Array, params: PyTree) -> Trajectory:
        check_batch(params, keys, self.params_batched)
        run = lambda _task, params, keys: self._compiled(params, keys)  # noqa: E731
        return _run_batch(run, None, params, keys, self.params_batched, None, self.mesh)


def compile_rollout(task: Task, policy: Policy, **kwargs: Any) -> CompiledRollout:
    """A :class:`CompiledRollout` of ``task`` under ``policy`` (keywords as its constructor)."""
    return CompiledRollout(task, policy, **kwargs)


def rollout_population(
    keys: jax.Array,
    task: Task,
    policy: Policy,
    population: PyTree,
    *,
    horizon: int | None = None,
    record: Record = "summary",
    mesh: Mesh | Literal["auto"] | None = "auto",
    early_exit: bool = True,
    chunk_steps: int = CHUNK_STEPS,
) -> Trajectory:
    """Roll out n episodes of each of λ parameter vectors in one compiled call.

    The shape policy search needs: one generation of λ candidates, each evaluated on n
    (noisy) episodes.

    Args:
      keys: (λ, n) episode keys: ``episode_keys(key, λ * n).reshape(λ, n)`` for typed keys
        (``jax.random.key``), ``.reshape(λ, n, 2)`` for raw ``PRNGKey`` keys.
      task, policy, horizon, record, mesh, early_exit, chunk_steps: as in :func:`rollout_batch`
        (the early exit waits for all λ·n episodes).
      population: policy parameters with a leading (λ,) axis on every leaf.

    Returns:
      a :class:`~mpjax.types.Trajectory` whose leaves have leading axes (λ, n).
    """
    keys = jnp.asarray(keys) if not isinstance(keys, jax.Array) else keys
    if keys.ndim < 2:
        raise ValueError(f"keys must have leading axes (λ, n); got shape {keys.shape}")
    lam, n = keys.shape[:2]
    sizes = {leaf.shape[0] if jnp.ndim(leaf) else None for leaf in jax.tree.leaves(population)}
    if sizes != {lam}:
        raise ValueError(f"population needs a leading axis of size λ={lam} on every leaf; got {sizes}")
    flat_params = jax.tree.map(lambda x: jnp.repeat(x, n, axis=0), population)
    flat = rollout_batch(
        keys.reshape(lam * n, *keys.shape[2:]),
        task,
        policy,
        flat_params,
        params_batched=True,
        horizon=horizon,
        record=record,
        mesh=mesh,
        early_exit=early_exit,
        chunk_steps=chunk_steps,
    )
    return jax.tree.map(lambda x: x.reshape(lam, n, *x.shape[1:]), flat)


@jax.jit
def _host_begin(keys: jax.Array, task: Task) -> tuple[_Carry, jax.Array]:
    """Reset B episodes: (carry, observations (B, O))."""
    carry = jax.vmap(lambda k: _init_carry(task, None, None, k))(keys)
    return carry, jax.vmap(task.observe)(carry.state)


@partial(jax.jit, static_argnames=("record",))
def _host_step(task: Task, carry: _Carry, obs: jax.Array, actions: jax.Array, t: jax.Array, record: str):
    """The engine's masked step t of B episodes with given actions (B, A): (carry, next obs, record)."""

    def one(c: _Carry, o: jax.Array, a: jax.Array):
        _, env_key = _step_keys(c, t)
        new, out = _advance(task, c, a, env_key, None)
        return new, task.observe(new.state), None if record == "summary" else _record(task, c, o, new, out, {})

    return jax.vmap(one)(carry, obs, actions)


@jax.jit
def _host_finish(task: Task, carry: _Carry, steps: dict | None) -> Trajectory:
    return jax.vmap(lambda c, s: _finish(task, c, s, time_axis=0))(carry, steps)


def rollout_host(
    keys: jax.Array,
    task: Task,
    act_batch: Callable[[np.ndarray, int], Any],
    *,
    horizon: int | None = None,
    record: Record = "full",
) -> Trajectory:
    """Roll out B episodes of a host policy that cannot be traced (e.g. scikit-learn).

    A Python loop over t: the host computes the actions of all B episodes from their
    observations, and the engine's own jitted, vmapped step applies them with its done /
    non-finite masking and key scheme. The result equals :func:`rollout_batch` of a policy
    that returns the same actions (without sharding).

    Args:
      keys: (B,) per-episode keys (reset and environment noise, as in :func:`rollout_batch`).
      task: the task (shared by all episodes).
      act_batch: ``act_batch(observations (B, O) numpy array, t int) -> actions (B, A)``
        (array-like, cast to the task's dtype and clipped to its bounds). It is called at
        every step, also for episodes that have ended (their actions are recorded, not
        applied); host policies draw their own random numbers.
      horizon: steps per episode; the task's horizon by default.
      record: ``"full"`` or ``"summary"``.

    Returns:
      a :class:`~mpjax.types.Trajectory` whose leaves have a leading (B,) axis
      (time-indexed ones are (B, T, ...)); ``extras`` is empty.
    """
    horizon = check_rollout_args(task, record, horizon)
    keys = jnp.asarray(keys)
    shape = (check_batch(None, keys, False), task.spec.action_dim)
    carry, obs = _host_begin(keys, task)
    steps = []
    for t in range(horizon):
        actions = jnp.asarray(act_batch(np.asarray(obs), t), task.action_low.dtype)
        if actions.shape != shape:
            raise ValueError(
                f"act_batch's actions for task {task.spec.name!r} must have shape {shape}; got {actions.shape}"
            )
        carry, obs, step = _host_step(task, carry, obs, actions, np.int32(t), record=record)
        steps.append(step)
    stacked = None
    if record == "full":
        stacked = jax.tree.map(lambda *x: jnp.stack(x, axis=1), *steps) | {"extras": {}}
    return _host_finish(task, carry, stacked)


def summarize(traj: Trajectory) -> Metrics:
    """Statistics of a batch of episodes (leading axis B) as a flat dict of arrays.

    Returns keys ``return_mean``, ``return_std``, ``return_min``, ``return_max`` (over the
    finite returns), ``length_mean``, ``terminated_rate``, ``nonfinite_count``, ``episodes``.
    """
    ret = jnp.atleast_1d(traj.episode_return)
    finite = jnp.isfinite(ret)
    count = jnp.maximum(finite.sum(), 1)
    mean = jnp.where(finite, ret, 0.0).sum() / count
    var = jnp.where(finite, (ret - mean) ** 2, 0.0).sum() / count
    return {
        "return_mean": mean,
        "return_std": jnp.sqrt(var),
        "return_min": jnp.where(finite, ret, jnp.inf).min(),
        "return_max": jnp.where(finite, ret, -jnp.inf).max(),
        "length_mean": jnp.atleast_1d(traj.length).mean(),
        "terminated_rate": jnp.atleast_1d(traj.terminated).mean(),
        "nonfinite_count": (~finite).sum(),
        "episodes": jnp.asarray(ret.shape[0]),
    }
