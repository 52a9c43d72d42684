"""The online data-collection / FQI / evaluation cycle of thesis Ch. 4 (library side: pure, no I/O).

An FQI learner is a batch method; the thesis runs it online in **cycles** (§4.2, §4.5):
collect episodes with the current policy, add them to the data set H, restart FQI on H,
evaluate the greedy policy. Notation (per cycle c = 1 … C):

  E_f, E_r     episodes from the task's fixed start / from random starts, T steps each
  H_c          data after c collections, N_c = c (E_f + E_r) T transitions
  π_c          the policy FQI returns on H_c (LAWER: Eq. 4.17; CE methods: CE-greedy + ε)
  R_c          accumulated (undiscounted) reward of one exploration-free episode of π_c from
               the fixed start (thesis §4.5: σ(s) = 0, ε = 0)

One run:  H_1 = collect(π_0);  for c = 1 … C: π_c = fit(H_c); R_c = evaluate(π_c);
H_{c+1} = H_c ∪ collect(π_c).  So a run of C cycles makes C collections (the last one is
dropped: it would only feed a cycle C+1) and C evaluations.

Episodes per cycle are the experiment's (thesis §4.5: pendulum 5 + 5 × 150 steps, acrobot
25 + 25 × 100, puddle worlds 20 + 20 × 50; ``tasks/experiments/lawer.py``).

A **method** (:class:`Method`) is what the loop needs of a learner: ``fit(key, H) ->
solution`` (one FQI run from scratch on the data) and ``act(solution, obs (ds,), key, explore)
-> (da,)``. JAX methods (LAWER, CE-LWR, CE-Net) are pure and jittable: :func:`cycle` is one
jittable step ``(state, key) -> (state, metrics)`` on a fixed-capacity data set, so a whole run
is a ``lax.scan`` and trials can be vmapped. Host methods (CE-Tree: scikit-learn) run the same
cycle with the rollout engine's host driver (:func:`mpjax.rollout.rollout_host`; :func:`run_host`).

**Chosen** where the texts are silent (spec part 1 §5):

* The first collection π_0 draws actions uniformly from the action box.
* Random starts are the task's ``start="random"`` distribution (tasks/*.py).
* :func:`run` grows the data set's capacity in powers of two of one cycle's data (the buffer
  is padded with invalid slots), so a run of C cycles compiles ⌈log₂ C⌉ + 1 times and never
  computes with more than twice the filled slots; :func:`cycle` keeps a fixed capacity (one
  compilation, the data set of the last cycle throughout).
* Transitions carry ``valid`` (steps after an episode ended, and the non-finite step of a
  diverged episode, are invalid) and ``terminal`` (the task's termination fired).

References: G. Neumann, PhD thesis (TU Graz 2012), Ch. 4 §4.2 and §4.5; D. Ernst et al.,
JMLR 6 (2005) (FQI online use).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from functools import partial
from typing import Any, cast

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

from mpjax._struct import config_dataclass, pytree_dataclass
from mpjax.rollout import Policy, rollout_batch, rollout_host
from mpjax.types import Key, Metrics, PyTree, Task, Trajectory
from mpjax.value import ce_fqi, fqi, lawer


@config_dataclass
class Config:
    """Static settings of the online loop.

    Attributes:
      n_cycles: C, data-collection / FQI / evaluation cycles per run (>= 1).
      n_fixed: E_f, episodes per collection from the fixed start (>= 0).
      n_random: E_r, episodes per collection from random starts (>= 0; E_f + E_r >= 1).
      horizon: T, steps per episode (also the evaluation horizon).
    """

    n_cycles: int
    n_fixed: int
    n_random: int
    horizon: int

    def __post_init__(self) -> None:
        for name, minimum in (("n_cycles", 1), ("n_fixed", 0), ("n_random", 0), ("horizon", 1)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < minimum:
                raise ValueError(f"Config.{name}={v!r} must be an integer >= {minimum}")
        if self.n_fixed + self.n_random < 1:
            raise ValueError(f"n_fixed + n_random = {self.n_fixed + self.n_random} must be >= 1")

    @property
    def per_cycle(self) -> int:
        """Transitions per collection, (E_f + E_r) T."""
        return (self.n_fixed + self.n_random) * self.horizon

    @property
    def capacity(self) -> int:
        """Transitions of a full run's data set, C (E_f + E_r) T."""
        return self.n_cycles * self.per_cycle


@dataclasses.dataclass(frozen=True)
class Method:
    """A learner as the online loop sees it (hashable: a static argument of the compiled cycle).

    Attributes:
      name: label.
      fit: ``fit(key, params, transitions) -> solution``: one FQI run from scratch (pure for
        JAX methods; the solution is a pytree). ``params`` is the method's Params pytree, a
        traced argument (sweeping τ or γ does not recompile).
      act: ``act(key, params, solution, obs (ds,), explore () bool) -> action (da,)`` (JAX methods).
      host: True for host methods (scikit-learn); they use ``act_batch`` instead of ``act``.
      act_batch: ``act_batch(rng, params, solution, obs (B, ds), explore (B,) bool) -> (B, da)`` numpy
        (``rng`` a numpy Generator).
    """

    name: str
    fit: Callable
    act: Callable | None = None
    host: bool = False
    act_batch: Callable | None = None

    def __post_init__(self) -> None:
        if self.host and self.act_batch is None:
            raise ValueError(f"method {self.name!r}: a host method needs act_batch")
        if not self.host and self.act is None:
            raise ValueError(f"method {self.name!r}: a JAX method needs act")


@dataclasses.dataclass(frozen=True)
class _MethodPolicy:
    """The rollout policy of a JAX method: params = (method params, solution, explore () bool)."""

    method: Method

    def __call__(self, params, obs, t, key):
        mparams, solution, explore = params
        return self.method.act(key, mparams, solution, obs, explore)


def _uniform_policy(params, obs, t, key):
    low, high = params
    return jax.random.uniform(key, low.shape, low.dtype, low, high)


def transitions_from(task: Task, traj: Trajectory) -> fqi.Transitions:
    """Flatten a batched :class:`~mpjax.types.Trajectory` (B episodes × T steps) to transitions.

    Returns:
      :class:`mpjax.value.fqi.Transitions` with N = B T rows: s (N, ds), a (N, da), r (N,),
      s_next (N, ds), terminal (N,), valid (N,).
    """
    # record="full": the time-indexed fields are arrays
    obs, actions = cast(jax.Array, traj.observations), cast(jax.Array, traj.actions)
    rewards, dones = cast(jax.Array, traj.rewards), cast(jax.Array, traj.dones)
    final_obs = jax.vmap(task.observe)(traj.final_state)  # (B, ds)
    next_obs = jnp.concatenate([obs[:, 1:], final_obs[:, None]], axis=1)
    done_before = jnp.concatenate([jnp.zeros_like(dones[:, :1]), dones[:, :-1]], axis=1)
    ends_here = dones & ~done_before
    valid = ~done_before & ~(ends_here & traj.nonfinite[:, None])
    terminal = ends_here & traj.terminated[:, None]
    b, t = rewards.shape
    flat = lambda x: x.reshape(b * t, *x.shape[2:])  # noqa: E731
    return fqi.make_transitions(
        flat(obs), flat(actions), flat(rewards), flat(next_obs), terminal=flat(terminal), valid=flat(valid)
    )


def _episode_keys(key: Key, config: Config):
    kf, kr = jax.random.split(key)
    return jax.random.split(kf, max(config.n_fixed, 1)), jax.random.split(kr, max(config.n_random, 1))


def collect(
    key: Key, task_fixed: Task, task_random: Task, policy: Policy, params: PyTree, config: Config
) -> fqi.Transitions:
    """E_f episodes from the fixed start and E_r from random starts with ``policy``; jittable.

    Returns:
      the :class:`~mpjax.value.fqi.Transitions` of one collection, N = (E_f + E_r) T rows.
    """
    kf, kr = _episode_keys(key, config)
    parts = []
    for task, keys, n in ((task_fixed, kf, config.n_fixed), (task_random, kr, config.n_random)):
        if n:
            traj = rollout_batch(keys[:n], task, policy, params, horizon=config.horizon, mesh=None)
            parts.append(transitions_from(task, traj))
    if len(parts) == 1:
        return parts[0]
    return fqi.append(fqi.append(_empty_like(parts[0], config.per_cycle), parts[0]), parts[1])


def _empty_like(tr, capacity: int):
    return fqi.empty_transitions(capacity, tr.s.shape[1], tr.a.shape[1], tr.s.dtype)


def collect_uniform(key: Key, task_fixed: Task, task_random: Task, config: Config) -> fqi.Transitions:
    """The first collection π_0: actions uniform in the action box (module docstring)."""
    params = (task_fixed.action_low, task_fixed.action_high)
    return collect(key, task_fixed, task_random, _uniform_policy, params, config)


def evaluate(key: Key, task_fixed: Task, method: Method, params: PyTree, solution: PyTree, horizon: int) -> Metrics:
    """One exploration-free episode of a JAX method from the fixed start (thesis §4.5).

    Returns:
      dict with ``return`` () the undiscounted accumulated reward, ``actions`` (T, da),
      ``observations`` (T, ds).
    """
    traj = rollout_batch(
        key[None],
        task_fixed,
        _MethodPolicy(method),
        (params, solution, jnp.zeros((), bool)),
        horizon=horizon,
        mesh=None,
    )
    actions, observations = cast(jax.Array, traj.actions), cast(jax.Array, traj.observations)  # record="full"
    return {"return": traj.episode_return[0], "actions": actions[0], "observations": observations[0]}


@pytree_dataclass
class State:
    """Carry of :func:`cycle`: the data set (fixed capacity) and the number of cycles done."""

    data: Any
    cycles: jax.Array


def init(key: Key, task_fixed: Task, task_random: Task, config: Config, capacity: int | None = None) -> State:
    """H_1 = the uniform-random collection, in a data set of ``capacity`` (default C (E_f + E_r) T)."""
    capacity = config.capacity if capacity is None else capacity
    if capacity < config.per_cycle:
        raise ValueError(f"capacity={capacity} must be >= one collection, {config.per_cycle}")
    first = collect_uniform(key, task_fixed, task_random, config)
    return State(fqi.append(_empty_like(first, capacity), first), jnp.ones((), jnp.int32))


def cycle(
    key: Key, task_fixed: Task, task_random: Task, method: Method, config: Config, params: PyTree, state: State
) -> tuple[State, Metrics]:
    """One cycle: π_c = fit(H_c), R_c = evaluate(π_c), H_{c+1} = H_c ∪ collect(π_c). Jittable.

    Args:
      key: PRNG key of this cycle.
      task_fixed: the task with its fixed start.
      task_random: the same task with random starts.
      method: a JAX :class:`Method` (static).
      config: :class:`Config` (static).
      params: the method's Params pytree.
      state: :class:`State`.

    Returns:
      ``(state, metrics)`` with metrics ``return`` (), ``actions`` (T, da), ``observations``
      (T, ds), ``n_valid`` () samples FQI saw, ``nonfinite`` () bool (evaluation return not
      finite).
    """
    k_fit, k_eval, k_col = jax.random.split(key, 3)
    solution = method.fit(k_fit, params, state.data)
    ev = evaluate(k_eval, task_fixed, method, params, solution, config.horizon)
    explore = (params, solution, jnp.ones((), bool))
    new = collect(k_col, task_fixed, task_random, _MethodPolicy(method), explore, config)
    metrics = ev | {"n_valid": state.data.valid.sum(), "nonfinite": ~jnp.isfinite(ev["return"])}
    return State(fqi.append(state.data, new), state.cycles + 1), metrics


def _grow(data, capacity: int):
    n = data.s.shape[0]
    if capacity <= n:
        return data
    pad = fqi.empty_transitions(capacity - n, data.s.shape[1], data.a.shape[1], data.s.dtype)
    return jax.tree.map(lambda a, b: jnp.concatenate([a, b]), data, pad)


def _bucket(config: Config, cycles: int) -> int:
    """Capacity for a data set of ``cycles`` collections: per-cycle × next power of two (≤ C)."""
    return config.per_cycle * min(config.n_cycles, 1 << max(0, (cycles - 1)).bit_length())


def _stack(history: list[dict]) -> dict:
    return {k: np.stack([np.asarray(h[k]) for h in history]) for k in history[0]}


def run(
    key: Key,
    task_fixed: Task,
    task_random: Task,
    method: Method,
    params: PyTree,
    config: Config,
    grow: bool = True,
) -> dict[str, np.ndarray]:
    """A whole learning run of a JAX method on the host loop (growing capacity; module docstring).

    ``grow=False`` keeps the full capacity from the start (one compilation; more compute).

    Returns:
      dict of numpy arrays over cycles: ``return`` (C,), ``actions`` (C, T, da), ``observations``
      (C, T, ds), ``n_valid`` (C,), ``nonfinite`` (C,), ``cycle_s`` (C,) wall time per cycle
      (including compilation).
    """
    if method.host:
        return run_host(key, task_fixed, task_random, method, params, config)
    bucket = (lambda c: _bucket(config, c)) if grow else (lambda c: config.capacity)
    k_init, k_run = jax.random.split(key)
    init_fn, step = _init_jit, _cycle_jit
    history = []
    t0 = time.perf_counter()
    state = init_fn(k_init, task_fixed, task_random, config, bucket(1))
    for c, k in enumerate(jax.random.split(k_run, config.n_cycles), start=1):
        state = state.replace(data=_grow(state.data, bucket(c + 1)) if c < config.n_cycles else state.data)
        state, metrics = step(k, task_fixed, task_random, method, config, params, state)
        metrics = jax.block_until_ready(metrics)
        history.append(metrics | {"cycle_s": time.perf_counter() - t0})
        t0 = time.perf_counter()
    return _stack(history)


def run_scan(key: Key, task_fixed: Task, task_random: Task, method: Method, params: PyTree, config: Config) -> Metrics:
    """A whole run as one ``lax.scan`` over cycles at full capacity (jittable, vmappable over keys).

    Returns:
      metrics of :func:`cycle` stacked over cycles (leading axis C).
    """
    k_init, k_run = jax.random.split(key)
    state = init(k_init, task_fixed, task_random, config)
    body = lambda s, k: cycle(k, task_fixed, task_random, method, config, params, s)  # noqa: E731
    _, metrics = jax.lax.scan(body, state, jax.random.split(k_run, config.n_cycles))
    return metrics


@partial(jax.jit, static_argnums=(2, 4))
def _run_scan_batch(task_fixed, task_random, method: Method, params, config: Config, keys):
    return jax.vmap(lambda k: run_scan(k, task_fixed, task_random, method, params, config))(keys)


_init_jit = jax.jit(init, static_argnums=(3, 4))
_collect_uniform_jit = jax.jit(collect_uniform, static_argnums=3)
_cycle_jit = jax.jit(cycle, static_argnums=(3, 4))


# ---------------------------------------------------------------------------------------------
# host methods (scikit-learn regressors)


def _host_rollout(task, method: Method, params, solution, keys, horizon: int, rng, explore):
    """B episodes of a host method through the engine's host driver; ``explore`` (B,) bool."""
    act_batch = method.act_batch
    if act_batch is None:
        raise ValueError(f"method {method.name!r} has no act_batch: host rollouts need a host method")
    return rollout_host(keys, task, lambda obs, t: act_batch(rng, params, solution, obs, explore), horizon=horizon)


def run_host(
    key: Key, task_fixed: Task, task_random: Task, method: Method, params: PyTree, config: Config
) -> dict[str, np.ndarray]:
    """:func:`run` for a host method (CE-Tree): same cycle, host-side rollouts and FQI.

    Per cycle one host rollout batches the evaluation episode (no exploration) with the E_f
    fixed-start collection episodes (the fixed-start task), and one the E_r random-start ones.
    The data set holds exactly the filled transitions (no padding: the host regressor's cost
    follows the valid samples). Returns the same dict as :func:`run`.
    """
    k_init, k_run = jax.random.split(key)
    data = _collect_uniform_jit(k_init, task_fixed, task_random, config)
    rng = np.random.default_rng(np.asarray(jax.random.key_data(k_run)).ravel())
    history = []
    for c, k in enumerate(jax.random.split(k_run, config.n_cycles), start=1):
        t0 = time.perf_counter()
        k_fit, k_eval, k_col = jax.random.split(k, 3)
        solution = method.fit(k_fit, params, data)
        last = c == config.n_cycles
        kf, kr = _episode_keys(k_col, config)
        n_f = 0 if last else config.n_fixed
        keys = jnp.concatenate([k_eval[None], kf[:n_f]])
        explore = np.arange(1 + n_f) > 0  # episode 0 evaluates (σ = 0, ε = 0)
        tr = _host_rollout(task_fixed, method, params, solution, keys, config.horizon, rng, explore)
        ev = {"return": tr.episode_return[0], "actions": tr.actions[0], "observations": tr.observations[0]}
        metrics = ev | {"n_valid": data.valid.sum(), "nonfinite": ~jnp.isfinite(ev["return"])}
        if not last:
            parts = [jax.tree.map(lambda x: x[1:], tr)] if n_f else []
            if config.n_random:
                explore_r = np.ones(config.n_random, bool)
                parts.append(
                    _host_rollout(
                        task_random, method, params, solution, kr[: config.n_random], config.horizon, rng, explore_r
                    )
                )
            for part, task in zip(parts, ([task_fixed] if n_f else []) + [task_random], strict=False):
                new = transitions_from(task, part)
                data = jax.tree.map(lambda a, b: jnp.concatenate([a, b]), data, new)
        history.append(jax.device_get(metrics) | {"cycle_s": time.perf_counter() - t0})
    return _stack(history)


# ---------------------------------------------------------------------------------------------
# the Ch. 4 learners as methods


@pytree_dataclass
class LawerSolution:
    """What LAWER's policy needs: the data set and the FQI result (:class:`mpjax.value.lawer.Result`)."""

    data: Any
    result: Any


@dataclasses.dataclass(frozen=True)
class _LawerFns:
    config: Any

    def fit(self, key, params, data):
        return LawerSolution(data, lawer.fit(self.config, params, data))

    def act(self, key, params, solution, obs, explore):
        mean, std = lawer.policy(self.config, params, solution.data, solution.result, obs)  # thesis Eq. 4.17
        noise = std * jax.random.normal(key, mean.shape, mean.dtype)
        return jnp.clip(mean + jnp.where(explore, noise, 0.0), params.action_low, params.action_high)


def lawer_method(config: lawer.Config, name: str = "LAWER") -> Method:
    """LAWER (:mod:`mpjax.value.lawer`) as a :class:`Method`; its params are :class:`mpjax.value.lawer.Params`.

    fit = :func:`mpjax.value.lawer.fit`; act = the Gaussian policy of Eq. 4.17 (its mean when not
    exploring).
    """
    fns = _LawerFns(config)
    return Method(name=name, fit=fns.fit, act=fns.act)


@dataclasses.dataclass(frozen=True)
class _CEFns:
    config: Any

    def fit(self, key, params, data):
        return ce_fqi.fit(key, self.config, params, data).model

    def act(self, key, params, model, obs, explore):
        return ce_fqi.act(key, self.config, params, model, obs, explore)

    def act_batch(self, rng, params, model, obs, explore):
        return ce_fqi.act_host(self.config, params, model, obs, rng, explore)


def ce_method(config: ce_fqi.Config, name: str | None = None) -> Method:
    """A CE-FQI baseline (:mod:`mpjax.value.ce_fqi`) as a :class:`Method` (host for CE-Tree);
    its params are :class:`mpjax.value.ce_fqi.Params`."""
    fns = _CEFns(config)
    label = name or {"tree": "CE-Tree", "lwr": "CE-LWR", "net": "CE-Net"}[config.q.regressor]
    if config.q.host:
        return Method(name=label, fit=fns.fit, host=True, act_batch=fns.act_batch)
    return Method(name=label, fit=fns.fit, act=fns.act)


def run_trials(
    keys: ArrayLike,
    task_fixed: Task,
    task_random: Task,
    method: Method,
    params: PyTree,
    config: Config,
    vmap: bool = False,
) -> dict[str, np.ndarray]:
    """Independent trials (one per key (n,)): vmapped :func:`run_scan` for JAX methods when ``vmap``
    (one compiled call for all trials, full capacity), else :func:`run` per trial.

    Returns:
      dict of numpy arrays with a leading trial axis (n, C, ...); ``wall_s`` (n,) per trial
      (for a vmapped group: the group's wall time divided by n).
    """
    keys = jnp.asarray(keys)
    if vmap and not method.host:
        t0 = time.perf_counter()
        out = _run_scan_batch(task_fixed, task_random, method, params, config, keys)
        out = jax.device_get(jax.block_until_ready(out))
        wall = (time.perf_counter() - t0) / keys.shape[0]
        return {k: np.asarray(v) for k, v in out.items()} | {"wall_s": np.full((keys.shape[0],), wall)}
    outs = []
    for k in keys:
        t0 = time.perf_counter()
        out = run(k, task_fixed, task_random, method, params, config)
        outs.append(out | {"wall_s": np.asarray(time.perf_counter() - t0)})
    return _stack(outs)
