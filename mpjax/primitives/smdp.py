r"""The SMDP executor of motion templates: a stateful policy that the rollout engine runs.

Executing motion templates (:mod:`mpjax.primitives.motion_templates`) is a continuous-time
semi-MDP (thesis Eqs. 7.1–7.2): at each decision time σ_k an agent picks a template m_p from
the allowed set A(σ_k) with its parameters w_p; the template runs until its termination
c_p fires, which is σ_{k+1}. One template execution is one SMDP transition
⟨s_k, (p, w_p), r_k, d_k, s_{k+1}⟩ with duration d_k, discounted by e^{−β d_k}.

Notation
--------
P templates in a library, W the largest k_p (parameter vectors are zero-padded to W), K the
maximum number of segments of an episode, T the horizon (control steps), Δt the control
step, β the SMDP discount rate, O / A the task's observation / action sizes, B episodes.

The executor is a policy
------------------------
:class:`Executor` is a :class:`mpjax.rollout.StatefulPolicy` with the engine's optional
hooks (``observe``, ``stop``); :func:`run_episode` / :func:`run_episodes` are thin wrappers
around :func:`mpjax.rollout.rollout` / :func:`mpjax.rollout.rollout_batch`, which own the
scan over time, the vmap over episodes, the keys and the done / non-finite masking. Its
params are :class:`SMDPParams` (``choose``'s parameters and β). Step t of an episode:

1. ``act``: if a decision is due (first step, or the previous template ended) and fewer than
   K segments were started: ``choose(params, key, Decision(obs, last_action, prev, allowed,
   segment, step)) -> (index () int, w (W,))``, key the engine's policy key of the step. The
   template runs from this step on; its duration in steps is round(d/Δt), at least 1 and at
   most T. If K segments were already used, ``stop`` ends the episode before the step
   (``segments_exhausted``). A choice outside A(σ_k) is executed and reported
   (``Segments.allowed``, ``SMDPEpisode.invalid_choice``). The action is u = u_p(obs, t_seg; w)
   with t_seg the time since the template started; the engine clips it to the task's bounds
   and steps the task (a terminated or non-finite step ends the episode; a non-finite one
   keeps the last finite state, flags ``nonfinite`` and makes the return −inf).
2. ``observe`` (the engine's :class:`~mpjax.rollout.Transition`): the segment accumulates
   r = Σ_j r_j and the SMDP reward r^β = Σ_j e^{−β j Δt} r_j (j the step within the segment;
   the discounting of Eqs. 7.1–7.2 inside a template).
3. The segment ends when its duration is reached, the episode terminates or turns
   non-finite, or at the horizon; a terminal template (m5, Ch. 10's m2) completing ends the
   episode after the step (``stop``; not ``terminated``). Its record: start and next
   observation, state snapshot and last torque (the extended state [o, u_t]), template
   index, padded parameters, duration (steps and seconds), r and r^β, done (the episode
   ended with this segment), terminated (the task's termination fired in it) and truncated
   (cut at the horizon or by non-finite values before its duration).

The task's terminal reward is added to the last segment (r^β: discounted by e^{−β d} of that
segment; :func:`episode`), so the segment rewards sum to the episode return. Keys are the
rollout engine's: the episode key splits into reset and run keys; step t uses
``fold_in(run_key, t)`` split into choose and environment keys.

All templates' torques are computed every step and one is selected (``lax.select_n``):
templates are a handful of elementwise expressions, and ``lax.switch`` under ``vmap`` with a
batched index evaluates every branch anyway, while on the unbatched CPU path a conditional
costs more than the few fused operations it would skip. The ``choose`` call, which may be
expensive (a regression over a data set), sits in a ``lax.cond`` so that unbatched
episodes evaluate it at decision points only (batched, ``cond`` becomes a select).

References
----------
G. Neumann, W. Maass, J. Peters. Learning complex motions by sequencing simpler motion
templates. ICML 2009 (thesis Ch. 7). G. Neumann, PhD thesis, TU Graz 2012, §5.2.3, Ch. 7
§7.2 (Eqs. 7.1–7.2).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from mpjax._checks import check_int
from mpjax._struct import config_dataclass, pytree_dataclass
from mpjax.primitives.motion_templates import START, TemplateLibrary, allowed_mask
from mpjax.rollout import Transition, check_batch, check_rollout_args, rollout, rollout_batch, snapshot
from mpjax.types import Key, PyTree, Task, Trajectory


@config_dataclass
class ExecutorConfig:
    """Static settings of the executor.

    Attributes:
      max_segments: K, the size of the segment record (an episode using more ends early).
      record: ``"summary"`` or ``"full"`` (also the per-step trajectory).
      horizon: control steps T; the task's horizon when None.
    """

    max_segments: int = 16
    record: str = "summary"
    horizon: int | None = None


@pytree_dataclass
class Decision:
    """What ``choose`` sees at a decision time σ_k.

    Attributes:
      obs: (O,) the task's observation.
      last_action: (A,) u_t, the last applied torque (zeros before the first step); [obs,
        last_action] is the extended state of templates that depend on u_t.
      prev: () int32, the previous template (−1 at the first decision).
      allowed: (P,) bool, A(σ_k).
      segment: () int32, k.
      step: () int32, the control step σ_k/Δt.
    """

    obs: jax.Array
    last_action: jax.Array
    prev: jax.Array
    allowed: jax.Array
    segment: jax.Array
    step: jax.Array


@pytree_dataclass
class Segments:
    """The K template executions of an episode (batched runs add a leading B axis).

    Attributes:
      valid: (K,) bool, the segment was executed (the first ``n_segments``).
      template: (K,) int32 index p.
      params: (K, W) parameter vector, zero-padded.
      allowed: (K,) bool, p was in A(σ_k).
      start_step: (K,) int32 σ_k/Δt.
      start_obs: (K, O) observation at σ_k.
      start_action: (K, A) u_t at σ_k (the extension of the state for m2/m4).
      start_state: (K, ...) the task's state snapshot at σ_k.
      duration_steps: (K,) int32 executed steps.
      duration: (K,) seconds, duration_steps · Δt.
      reward: (K,) Σ_j r_j (+ the terminal reward for the last segment).
      discounted_reward: (K,) Σ_j e^{−β j Δt} r_j (+ e^{−β d} × terminal reward, last segment).
      next_obs, next_action, next_state: as ``start_*`` at the segment's end (s′, u_t′).
      done: (K,) bool, the episode ended with this segment.
      terminated: (K,) bool, the task's termination fired in this segment.
      truncated: (K,) bool, cut at the horizon or by non-finite values before its duration.
    """

    valid: jax.Array
    template: jax.Array
    params: jax.Array
    allowed: jax.Array
    start_step: jax.Array
    start_obs: jax.Array
    start_action: jax.Array
    start_state: PyTree
    duration_steps: jax.Array
    duration: jax.Array
    reward: jax.Array
    discounted_reward: jax.Array
    next_obs: jax.Array
    next_action: jax.Array
    next_state: PyTree
    done: jax.Array
    terminated: jax.Array
    truncated: jax.Array


@pytree_dataclass
class SMDPEpisode:
    """Result of :func:`run_episode` (batched: a leading B axis on every leaf).

    Attributes:
      segments: :class:`Segments`.
      n_segments: () int32, executed segments.
      trajectory: the per-step :class:`~mpjax.types.Trajectory` (time-indexed fields None
        unless ``record="full"``; extras ``segment`` and ``template`` (T,) int32, −1 after
        the end) with the episode's return, length, terminated and nonfinite flags.
      segments_exhausted: () bool, the episode ended because K segments were used.
      invalid_choice: () bool, some chosen template was outside A(σ_k) (or out of range).
    """

    segments: Segments
    n_segments: jax.Array
    trajectory: Trajectory
    segments_exhausted: jax.Array
    invalid_choice: jax.Array


@pytree_dataclass
class Schedule:
    """Parameters of :func:`fixed_schedule`: ``templates`` (K,) int32 and ``params`` (K, W)."""

    templates: jax.Array
    params: jax.Array


def make_schedule(library: TemplateLibrary, steps: list[tuple[int | str, Any]], dtype: Any = jnp.float32) -> Schedule:
    """A :class:`Schedule` from ``[(template index or name, params vector or Params), ...]``."""
    if not steps:
        raise ValueError("steps must list at least one (template, params) pair")
    indices, vectors = [], []
    for template, params in steps:
        index = library.index(template) if isinstance(template, str) else int(template)
        w = params.to_vector() if hasattr(params, "to_vector") else jnp.asarray(params, dtype)
        indices.append(index)
        vectors.append(library.pad(index, w.astype(dtype)))
    return Schedule(templates=jnp.asarray(indices, jnp.int32), params=jnp.stack(vectors))


def fixed_schedule(params: Schedule, key: Key, decision: Decision) -> tuple[jax.Array, jax.Array]:
    """An open-loop ``choose``: the k-th decision takes ``params.templates[k]`` with
    ``params.params[k]`` (the last entry repeats beyond the schedule)."""
    k = jnp.minimum(decision.segment, params.templates.shape[0] - 1)
    return params.templates[k], params.params[k]


Choose = Callable[[PyTree, Key, Decision], tuple[jax.Array, jax.Array]]


@pytree_dataclass
class SMDPParams:
    """The executor's params (traced): ``choose``'s parameters (any pytree) and β () (1/s)."""

    choose: PyTree
    beta: jax.Array


@pytree_dataclass
class ExecutorState:
    """The executor's policy state (per episode; the engine carries and freezes it).

    Attributes:
      need_decision: () bool, the next step starts a segment (σ_k).
      segment: () int32, k: segments ended so far (the running one's index).
      prev: () int32, the previous template (``START`` before the first decision).
      template: () int32, the running template p; params (W,) its w_p.
      start_obs, start_action: (O,), (A,) observation and u_t at σ_k.
      last_action: (A,) u_t, the last applied torque.
      seg_step, seg_len: () int32, steps run in the segment and its duration in steps.
      seg_reward, seg_discounted: () r and r^β of the segment so far.
      exhausted: () bool, the episode ended because K segments were used.
      invalid: () bool, some choice was outside A(σ_k).
      decided, choice_ok: () bool, a decision was made at this step / it was allowed (set by
        ``act``, consumed and cleared by ``observe``, which writes the segment's start record).
      ended: () bool, the episode has ended (mirrors the engine's done; the state does not
        change after it: every update is masked by ``active``, a decision or a segment end).
      buffers: :class:`Segments`, the records so far (without the terminal reward).
    """

    need_decision: jax.Array
    segment: jax.Array
    prev: jax.Array
    template: jax.Array
    params: jax.Array
    start_obs: jax.Array
    start_action: jax.Array
    last_action: jax.Array
    seg_step: jax.Array
    seg_len: jax.Array
    seg_reward: jax.Array
    seg_discounted: jax.Array
    exhausted: jax.Array
    invalid: jax.Array
    decided: jax.Array
    choice_ok: jax.Array
    ended: jax.Array
    buffers: Segments


def _select(index: jax.Array, values: list[jax.Array]) -> jax.Array:
    return values[0] if len(values) == 1 else jax.lax.select_n(index, *values)


def _write(buffers: Segments, index: jax.Array, flag: jax.Array, **values: Any) -> Segments:
    """Set ``values`` at segment ``index`` where ``flag`` (an out-of-range index is dropped)."""
    k = buffers.valid.shape[0]
    at = jnp.where(flag, index, k)
    new = {
        name: jax.tree.map(lambda b, v: b.at[at].set(jnp.asarray(v, b.dtype), mode="drop"), getattr(buffers, name), v)
        for name, v in values.items()
    }
    return dataclasses.replace(buffers, **new)


def _call_choose(choose: Choose, params: PyTree, key: Key, decision: Decision, library: TemplateLibrary, dtype):
    out = choose(params, key, decision)
    if not isinstance(out, tuple) or len(out) != 2:
        raise ValueError("choose must return (template index () int, params vector (W,))")
    index, w = jnp.asarray(out[0]), jnp.asarray(out[1])
    if index.shape != () or not jnp.issubdtype(index.dtype, jnp.integer):
        raise ValueError(f"choose's template index must be a scalar integer; got shape {index.shape}, {index.dtype}")
    if w.shape != (library.n_params,):
        raise ValueError(f"choose's params vector must have shape ({library.n_params},) (W, padded); got {w.shape}")
    return index.astype(jnp.int32), w.astype(dtype)


@config_dataclass
class Executor:
    """The SMDP executor as a stateful policy of :mod:`mpjax.rollout` (module docstring).

    Build it with :func:`executor`; its params are :class:`SMDPParams`, its state an
    :class:`ExecutorState`; the final state of a rollout (``Trajectory.policy_state``) gives
    the :class:`SMDPEpisode` through :func:`episode`. Hashable (a static argument).

    Attributes:
      library: the :class:`~mpjax.primitives.motion_templates.TemplateLibrary`.
      choose: ``choose(params, key, decision) -> (index () int, w (W,))``.
      max_segments: K.
      horizon: T; must be the rollout's horizon (the last step truncates the segment).
      dt: Δt, the task's control step (s).
      dtype: name of the task's action dtype.
      obs_dim, action_dim: O and A.
      snapshot: (treedef, leaves as ``jax.ShapeDtypeStruct``) of the task's state snapshot
        (:func:`mpjax.rollout.snapshot`), the shape of the segments' start and next states.
    """

    library: TemplateLibrary
    choose: Choose
    max_segments: int
    horizon: int
    dt: float
    dtype: str
    obs_dim: int
    action_dim: int
    snapshot: tuple

    def init(self, key: Key, params: SMDPParams, observation: jax.Array) -> ExecutorState:
        """The state before the first decision (no segment, u_t = 0)."""
        del key, params, observation
        dtype, k = jnp.dtype(self.dtype), self.max_segments
        o, a, w = self.obs_dim, self.action_dim, self.library.n_params
        zeros = lambda *shape, dt=dtype: jnp.zeros((k, *shape), dt)  # noqa: E731
        treedef, leaves = self.snapshot
        snap = jax.tree.unflatten(treedef, [jnp.zeros((k, *x.shape), x.dtype) for x in leaves])
        false, zero = jnp.zeros((), bool), jnp.zeros((), jnp.int32)
        buffers = Segments(
            valid=zeros(dt=bool),
            template=zeros(dt=jnp.int32),
            params=zeros(w),
            allowed=zeros(dt=bool),
            start_step=zeros(dt=jnp.int32),
            start_obs=zeros(o),
            start_action=zeros(a),
            start_state=snap,
            duration_steps=zeros(dt=jnp.int32),
            duration=zeros(),
            reward=zeros(),
            discounted_reward=zeros(),
            next_obs=zeros(o),
            next_action=zeros(a),
            next_state=snap,
            done=zeros(dt=bool),
            terminated=zeros(dt=bool),
            truncated=zeros(dt=bool),
        )
        return ExecutorState(
            need_decision=jnp.ones((), bool),
            segment=zero,
            prev=jnp.asarray(START, jnp.int32),
            template=zero,
            params=jnp.zeros((w,), dtype),
            start_obs=jnp.zeros((o,), dtype),
            start_action=jnp.zeros((a,), dtype),
            last_action=jnp.zeros((a,), dtype),
            seg_step=zero,
            seg_len=jnp.ones((), jnp.int32),
            seg_reward=jnp.zeros((), dtype),
            seg_discounted=jnp.zeros((), dtype),
            exhausted=false,
            invalid=false,
            decided=false,
            choice_ok=false,
            ended=false,
            buffers=buffers,
        )

    def _duration_steps(self, index: jax.Array, w: jax.Array) -> jax.Array:
        """round(d/Δt) of template ``index``, clipped to [1, T] (NaN → 1)."""
        durations = [tpl.duration(w[: tpl.n_params]) for tpl in self.library.templates]
        d = _select(index, [jnp.asarray(x, w.dtype) for x in durations])
        steps = jnp.clip(jnp.round(d / self.dt), 1, self.horizon)
        return jnp.where(jnp.isnan(steps), 1, steps).astype(jnp.int32)

    def act(
        self, params: SMDPParams, state: ExecutorState, observation: jax.Array, t: jax.Array, key: Key
    ) -> tuple[jax.Array, ExecutorState, dict]:
        """Step 1 of the module docstring: decide at σ_k, then the running template's torque (A,)."""
        dtype, lib, obs = jnp.dtype(self.dtype), self.library, observation
        wants = ~state.ended & state.need_decision
        exhausted = wants & (state.segment >= self.max_segments)
        decide = wants & ~exhausted
        allowed = allowed_mask(lib, state.prev)
        decision = Decision(
            obs=obs, last_action=state.last_action, prev=state.prev, allowed=allowed, segment=state.segment, step=t
        )
        raw_index, w_new = jax.lax.cond(
            decide,
            lambda: _call_choose(self.choose, params.choose, key, decision, lib, dtype),
            lambda: (state.template, state.params),
        )
        index = jnp.clip(raw_index, 0, lib.n_templates - 1)
        choice_ok = (raw_index == index) & allowed[index]
        template = jnp.where(decide, index, state.template)
        w = jnp.where(decide, w_new, state.params)
        start_obs = jnp.where(decide, obs, state.start_obs)
        start_action = jnp.where(decide, state.last_action, state.start_action)
        seg_step = jnp.where(decide, 0, state.seg_step)

        # the running template's torque (all templates computed, one selected; module docstring)
        t_seg = seg_step.astype(dtype) * self.dt
        actions = [
            jnp.asarray(tpl.action(w[: tpl.n_params], t_seg, obs, start_obs, start_action), dtype)
            for tpl in lib.templates
        ]
        new = dataclasses.replace(
            state,
            need_decision=state.need_decision & ~decide,
            template=template,
            params=w,
            start_obs=start_obs,
            start_action=start_action,
            seg_step=seg_step,
            seg_len=jnp.where(decide, self._duration_steps(index, w_new), state.seg_len),
            seg_reward=jnp.where(decide, jnp.zeros_like(state.seg_reward), state.seg_reward),
            seg_discounted=jnp.where(decide, jnp.zeros_like(state.seg_discounted), state.seg_discounted),
            exhausted=state.exhausted | exhausted,
            invalid=state.invalid | (decide & ~choice_ok),
            decided=decide,
            choice_ok=decide & choice_ok,
        )
        running = ~state.ended & ~exhausted
        extras = {"segment": jnp.where(running, state.segment, -1), "template": jnp.where(running, template, -1)}
        return _select(template, actions), new, extras

    def observe(self, params: SMDPParams, state: ExecutorState, transition: Transition) -> ExecutorState:
        """Steps 2–3 of the module docstring: accumulate the segment's rewards, write its records."""
        dtype, tr = jnp.dtype(self.dtype), transition
        active, finite = tr.active, tr.finite
        t_seg = state.seg_step.astype(dtype) * self.dt
        # SMDP reward of the segment: Σ_j e^{−β j Δt} r_j (thesis Eqs. 7.1–7.2)
        seg_reward = state.seg_reward + tr.reward
        seg_discounted = state.seg_discounted + jnp.exp(-params.beta * t_seg).astype(dtype) * tr.reward
        seg_step = state.seg_step + active.astype(jnp.int32)
        last_action = jnp.where(active & finite, tr.action, state.last_action)

        # end of the segment (template termination c_p, task termination, NaN, horizon)
        complete = seg_step >= state.seg_len
        terminal_template = _select(state.template, [jnp.asarray(tpl.terminal) for tpl in self.library.templates])
        ends_by_template = active & finite & complete & terminal_template
        at_horizon = tr.t == self.horizon - 1
        ends = active & (complete | tr.terminated | ~finite | at_horizon)
        done = tr.done | ends_by_template
        buffers = _write(
            state.buffers,
            state.segment,
            state.decided,
            valid=True,
            template=state.template,
            params=state.params,
            allowed=state.choice_ok,
            start_step=tr.t,
            start_obs=tr.observation,
            start_action=state.start_action,
            start_state=tr.state,
        )
        buffers = _write(
            buffers,
            state.segment,
            ends,
            duration_steps=seg_step,
            duration=seg_step.astype(dtype) * self.dt,
            reward=seg_reward,
            discounted_reward=seg_discounted,
            next_obs=tr.next_observation,
            next_action=last_action,
            next_state=tr.next_state,
            done=done | at_horizon,
            terminated=tr.terminated,
            truncated=~complete & ~tr.terminated,
        )
        return dataclasses.replace(
            state,
            need_decision=state.need_decision | ends,
            segment=state.segment + ends.astype(jnp.int32),
            prev=jnp.where(ends, state.template, state.prev),
            last_action=last_action,
            seg_step=seg_step,
            seg_reward=seg_reward,
            seg_discounted=seg_discounted,
            decided=jnp.zeros((), bool),  # consumed: the start record is written
            choice_ok=jnp.zeros((), bool),
            ended=done,
            buffers=buffers,
        )

    def stop(self, params: SMDPParams, state: ExecutorState) -> jax.Array:
        """() bool: K segments used (before the step) or a terminal template completed (after)."""
        del params
        return state.exhausted | state.ended


def _check_library(task: Task, library: Any, config: Any) -> tuple[ExecutorConfig, int]:
    config = ExecutorConfig() if config is None else config
    if not isinstance(library, TemplateLibrary):
        raise ValueError(f"library={library!r} must be a TemplateLibrary (e.g. torque_templates(...))")
    if not isinstance(config, ExecutorConfig):
        raise ValueError(f"config={config!r} must be an ExecutorConfig")
    check_int("ExecutorConfig.max_segments", config.max_segments, 1)
    horizon = check_rollout_args(task, config.record, config.horizon)
    spec = task.spec
    if library.n_joints != spec.action_dim:
        raise ValueError(
            f"library n_joints={library.n_joints} must equal the action size {spec.action_dim} of task {spec.name!r}"
        )
    if any(tpl.reads_state for tpl in library.templates) and spec.obs_dim < 2 * library.n_joints:
        raise ValueError(
            f"templates read [q, q̇] = obs[:{2 * library.n_joints}]; task {spec.name!r} has obs_dim={spec.obs_dim}"
        )
    return config, horizon


def executor(task: Task, library: TemplateLibrary, choose: Choose, config: ExecutorConfig | None = None) -> Executor:
    """The :class:`Executor` of ``library`` and ``choose`` for ``task`` (validated; also under ``jit``).

    Run it with ``rollout(key, task, policy, SMDPParams(choose_params, beta),
    horizon=policy.horizon)`` (or ``rollout_batch``; per-episode ``choose_params`` with a
    shared β: ``params_batched=SMDPParams(choose=True, beta=False)``) and read the segments
    with :func:`episode`; :func:`run_episode` / :func:`run_episodes` do exactly that.
    """
    config, horizon = _check_library(task, library, config)
    shape = jax.eval_shape(lambda tk: snapshot(tk, tk.reset(jax.random.PRNGKey(0))), task)
    leaves, treedef = jax.tree.flatten(shape)
    return Executor(
        library=library,
        choose=choose,
        max_segments=config.max_segments,
        horizon=horizon,
        dt=task.spec.dt,
        dtype=np.dtype(task.action_low.dtype).name,
        obs_dim=task.spec.obs_dim,
        action_dim=task.spec.action_dim,
        snapshot=(treedef, tuple(jax.ShapeDtypeStruct(x.shape, x.dtype) for x in leaves)),
    )


def episode(trajectory: Trajectory, beta: float | jax.Array) -> SMDPEpisode:
    """The :class:`SMDPEpisode` of one executor rollout (``trajectory.policy_state`` an
    :class:`ExecutorState`): the task's terminal reward goes to the last segment (batched:
    ``jax.vmap``)."""
    state: ExecutorState = trajectory.policy_state
    buf, terminal = state.buffers, trajectory.terminal_reward
    is_last = jnp.arange(buf.valid.shape[0]) == state.segment - 1
    discount_end = jnp.exp(-beta * buf.duration).astype(buf.duration.dtype)
    segments = dataclasses.replace(
        buf,
        reward=buf.reward + jnp.where(is_last, terminal, 0),
        discounted_reward=buf.discounted_reward + jnp.where(is_last, discount_end * terminal, 0),
        done=buf.done | is_last,
    )
    return SMDPEpisode(
        segments=segments,
        n_segments=state.segment,
        trajectory=dataclasses.replace(trajectory, policy_state=None),
        segments_exhausted=state.exhausted,
        invalid_choice=state.invalid,
    )


@partial(jax.jit, static_argnames=("library", "choose", "config"))
def _run_one(task, library, choose, choose_params, key, beta, config):
    policy = executor(task, library, choose, config)
    params = SMDPParams(choose=choose_params, beta=beta)
    traj = rollout(key, task, policy, params, horizon=policy.horizon, record=config.record)
    return episode(traj, beta)


@partial(jax.jit, static_argnames=("library", "choose", "config", "params_batched"))
def _run_many(task, library, choose, choose_params, keys, beta, config, params_batched):
    policy = executor(task, library, choose, config)
    batched = SMDPParams(choose=True, beta=False) if params_batched else False  # β is shared
    traj = rollout_batch(
        keys,
        task,
        policy,
        SMDPParams(choose=choose_params, beta=beta),
        params_batched=batched,
        horizon=policy.horizon,
        record=config.record,
        mesh=None,
    )
    return jax.vmap(episode, in_axes=(0, None))(traj, beta)


def run_episode(
    key: Key,
    task: Task,
    library: TemplateLibrary,
    choose: Choose,
    choose_params: PyTree,
    *,
    beta: float | jax.Array = 0.2,
    config: ExecutorConfig | None = None,
) -> SMDPEpisode:
    """Run one episode of ``task`` as a sequence of motion templates (one compiled rollout).

    Args:
      key: the episode's PRNG key.
      task: a :class:`~mpjax.types.Task`.
      library: the static :class:`~mpjax.primitives.motion_templates.TemplateLibrary`.
      choose: ``choose(choose_params, key, decision: Decision) -> (index () int, w (W,))``,
        a hashable, stable function (static argument), e.g. :func:`fixed_schedule`.
      choose_params: its parameters (any pytree).
      beta: SMDP discount rate β (1/s); traced, thesis Ch. 7 uses 0.2.
      config: :class:`ExecutorConfig` (K, record, horizon); its defaults when None.

    Returns:
      :class:`SMDPEpisode` with segments (K, ...) and, for ``record="full"``, the (T, ...)
      per-step trajectory.
    """
    config, _ = _check_library(task, library, config)
    beta = jnp.asarray(beta, task.action_low.dtype)
    return _run_one(task, library, choose, choose_params, key, beta, config=config)


def run_episodes(
    keys: jax.Array,
    task: Task,
    library: TemplateLibrary,
    choose: Choose,
    choose_params: PyTree,
    *,
    beta: float | jax.Array = 0.2,
    params_batched: bool = False,
    config: ExecutorConfig | None = None,
) -> SMDPEpisode:
    """Run B episodes in one compiled call (the engine vmaps the step inside its scan body).

    Args:
      keys: (B,) episode keys (:func:`mpjax.rollout.episode_keys`).
      task, library, choose, beta, config: as in :func:`run_episode`.
      choose_params: shared by all episodes, or with a leading (B,) axis on every leaf when
        ``params_batched``.
      params_batched: whether ``choose_params`` carries the episode axis.

    Returns:
      :class:`SMDPEpisode` with a leading (B,) axis on every leaf.
    """
    config, _ = _check_library(task, library, config)
    keys = jnp.asarray(keys) if not isinstance(keys, jax.Array) else keys
    check_batch(choose_params, keys, params_batched)
    beta = jnp.asarray(beta, task.action_low.dtype)
    return _run_many(task, library, choose, choose_params, keys, beta, config=config, params_batched=params_batched)


__all__ = [
    "Choose",
    "Decision",
    "Executor",
    "ExecutorConfig",
    "ExecutorState",
    "SMDPEpisode",
    "SMDPParams",
    "Schedule",
    "Segments",
    "episode",
    "executor",
    "fixed_schedule",
    "make_schedule",
    "run_episode",
    "run_episodes",
]
