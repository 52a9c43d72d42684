"""The policy-search protocol: ask/tell methods, box bounds, fitness hygiene, one-scan drivers.

Every method of :mod:`mpjax.search` is a module with a frozen ``Config`` (static sizes and
switches, at least ``n`` and ``popsize``), a ``Params`` pytree of hyperparameters
(``default_params(config, **overrides)``; vmappable and differentiable) and a ``State``
pytree of iterates (at least ``mean`` (n,) and ``generation`` () int32), and four pure
functions:

    init(key, mean, config, params)            -> State
    ask(key, state, config, params)            -> (samples (λ, n), State)
    tell(state, samples, evaluation, config, params) -> (State, Metrics)
    center(state)                              -> (n,) the current solution estimate

``evaluation`` is what the method learns from (:class:`Evaluation`): for the episode-based
methods (CMA-ES, CEM, PGPE, finite differences, RWR) the fitness (λ,) of the samples; for the
step-based methods (REINFORCE, eNAC, PoWER, PI²) a record of the rollouts (their per-step
exploration noise and rewards, see :mod:`mpjax.search.step_based`).

**The base owns the protocol; a method owns only its maths.** A method module registers a
:class:`Method` with its ``start`` (the initial State from a validated mean), ``ask``, ``update``
and ``center``; :meth:`Method.init` and :meth:`Method.tell` (which the module re-exports as
its ``init``/``tell``) do what every method needs around them: the shape checks of mean,
samples and evaluation, the cast of samples, costs and Params to the state's dtype, the
non-finite hygiene (:func:`sanitize`, reported as metric ``nonfinite``) and the
``generation`` counter. ``update(state, samples, told, config, params)`` receives a
:class:`Fitness` (fitness methods) or the method's prepared rollout record.

Methods are registered in :data:`METHODS`, and the drivers :func:`minimize` / :func:`run` run
a whole search — ask → repair into the bounds → evaluate → tell, with best-so-far tracking
and optional stopping rules (:mod:`mpjax.search.stopping`) — as one ``lax.scan``;
``jax.vmap`` over the key (and mean, params) gives many independent runs in one call.
:func:`run_to_target` runs until a target cost and returns the evaluations it used.

Conventions (**chosen**, one for the whole project):

* **Cost is minimised.** ``maximize=True`` in the drivers negates a reward-valued objective
  (the thesis writes rewards; VIP needs costs, cost = −reward). Fitness as seen by ``tell`` is
  always a cost.
* **Non-finite fitness is worst.** :func:`sanitize` replaces NaN/±inf costs by the worst
  finite cost of the generation plus one (or 0 when none is finite), so ranks and weighted
  averages stay finite; the count is reported as metric ``nonfinite``. A traced sample with a
  NaN/inf entry is told as the centre with the worst cost (``nonfinite_samples``), and a
  state update that is not finite is not taken (``rejected``): the one place for all methods.
* **Box bounds** (the thesis scales parameters to [0, 1]) are applied by the driver, not the
  methods: ``"clip"`` evaluates the sample clipped into the box and tells the method the
  sample itself (Hansen's repair: the search distribution is not distorted);
  ``"penalty"`` does the same and adds ``penalty_weight · ‖x − clip(x)‖²`` to the cost
  (it keeps the mean from drifting out of the box); ``"reflect"`` mirrors the sample at the
  violated bounds (periodically, so any distance maps into the box) and tells the method the
  reflected sample. ``None``: unbounded.
"""

from __future__ import annotations

import dataclasses
import enum
import warnings
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import numpy.typing as npt
from jax.typing import ArrayLike

from mpjax import _checks
from mpjax._registry import Registry
from mpjax._struct import field_names, pytree_dataclass, static_field
from mpjax.search import _common
from mpjax.search import stopping as stop_rules
from mpjax.types import Key, Metrics, PyTree

BOUND_MODES = ("clip", "penalty", "reflect")


@pytree_dataclass
class Bounds:
    """A box [low, high] (each (n,)) and how samples outside it are handled (module docstring)."""

    low: jax.Array
    high: jax.Array
    mode: str = static_field(default="clip")
    penalty_weight: float = static_field(default=1e3)


def make_bounds(
    low: npt.ArrayLike, high: npt.ArrayLike, mode: str = "clip", penalty_weight: float = 1e3, n: int | None = None
) -> Bounds:
    """Validated :class:`Bounds`; scalars broadcast to (n,) when ``n`` is given.

    Raises:
      ValueError: unknown mode, shape mismatch, non-finite bounds or low ≥ high anywhere.
    """
    if mode not in BOUND_MODES:
        raise ValueError(f"bounds mode={mode!r} is not known; allowed: {', '.join(BOUND_MODES)}")
    low, high = np.asarray(low, np.float64), np.asarray(high, np.float64)
    if n is not None:
        low, high = np.broadcast_to(low, (n,)), np.broadcast_to(high, (n,))
    if low.shape != high.shape or low.ndim != 1:
        raise ValueError(f"bounds low {low.shape} and high {high.shape} must be vectors of the same shape (n,)")
    if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
        raise ValueError("bounds must be finite (use bounds=None for an unbounded search)")
    bad = np.flatnonzero(low >= high)
    if bad.size:
        i = int(bad[0])
        raise ValueError(f"bounds need low < high in every dimension; dimension {i} has low={low[i]} ≥ high={high[i]}")
    if not penalty_weight >= 0:
        raise ValueError(f"penalty_weight={penalty_weight!r} must be ≥ 0")
    return Bounds(
        low=jnp.asarray(low, jnp.float32),
        high=jnp.asarray(high, jnp.float32),
        mode=mode,
        penalty_weight=float(penalty_weight),
    )


def repair(bounds: Bounds | None, samples: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Map samples (λ, n) into the box.

    Returns:
      (evaluated (λ, n), told (λ, n), penalty (λ,)): where to evaluate the objective, what
      to tell the method, and the cost to add.
    """
    if bounds is None:
        return samples, samples, jnp.zeros(samples.shape[:1], samples.dtype)
    # (1, n) against (λ, n): explicit, so strict rank promotion holds.
    low, high = bounds.low.astype(samples.dtype)[None], bounds.high.astype(samples.dtype)[None]
    if bounds.mode == "reflect":
        width = high - low
        u = jnp.mod(samples - low, 2 * width)  # periodic reflection: [0, 2w) → [0, w]
        reflected = low + jnp.where(u > width, 2 * width - u, u)
        return reflected, reflected, jnp.zeros(samples.shape[:1], samples.dtype)
    clipped = jnp.clip(samples, low, high)
    penalty = jnp.zeros(samples.shape[:1], samples.dtype)
    if bounds.mode == "penalty":
        penalty = bounds.penalty_weight * jnp.sum((samples - clipped) ** 2, axis=-1)
    return clipped, samples, penalty


def sanitize(fitness: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Replace non-finite costs (λ,) by the worst finite cost + 1 (0 if none is finite).

    Returns:
      (clean fitness (λ,), number of non-finite entries ()).
    """
    finite = jnp.isfinite(fitness)
    worst = jnp.max(jnp.where(finite, fitness, -jnp.inf))
    worst = jnp.where(jnp.isfinite(worst), worst + 1.0, 0.0)
    return jnp.where(finite, fitness, worst), jnp.sum(~finite).astype(jnp.int32)


def check_samples(samples: jax.Array, popsize: int, n: int, name: str = "samples") -> None:
    """Raise ``ValueError`` unless samples has shape (popsize, n)."""
    if tuple(samples.shape) != (popsize, n):
        raise ValueError(f"{name} has shape {tuple(samples.shape)}; expected (popsize={popsize}, n={n})")


def check_fitness(fitness: jax.Array, popsize: int) -> None:
    """Raise ``ValueError`` unless fitness has shape (popsize,)."""
    if tuple(fitness.shape) != (popsize,):
        raise ValueError(f"fitness has shape {tuple(fitness.shape)}; expected (popsize={popsize},)")


def check_sigma(sigma: ArrayLike, name: str = "sigma0") -> None:
    """Raise ``ValueError`` for a concrete step size that is not positive and finite."""
    if isinstance(sigma, jax.core.Tracer):
        return
    value = np.asarray(sigma)
    if not (np.all(np.isfinite(value)) and np.all(value > 0)):
        raise ValueError(f"{name}={value!r} must be positive and finite")


class Evaluation(enum.StrEnum):
    """What a method's ``tell`` learns from."""

    FITNESS = "fitness"  # the costs (λ,) of the samples
    ROLLOUTS = "rollouts"  # a step-based record of the rollouts, with a ``cost`` field (λ,)


@pytree_dataclass
class Fitness:
    """What a fitness method's ``update`` receives besides the samples.

    Attributes:
      raw: (λ,) the costs as given, in the state's dtype (may hold non-finite values).
      clean: (λ,) the same with non-finite costs replaced by the worst (:func:`sanitize`).
    """

    raw: jax.Array
    clean: jax.Array


def params_with(params: PyTree, **values: Any) -> PyTree:
    """``params`` with the named fields replaced, each cast to that field's dtype.

    What every method's ``default_params(config, **overrides)`` applies to its defaults, so
    ``cmaes.default_params(config, sigma0=0.3)`` and ``pgpe.default_params(config,
    lr_mean=0.1)`` read alike.

    Raises:
      ValueError: a name that is not a field of ``params``.
    """
    names = field_names(params)
    unknown = [k for k in values if k not in names]
    if unknown:
        raise ValueError(f"{type(params).__name__} has no field(s) {unknown}; fields: {', '.join(names)}")
    cast = {}
    for k, v in values.items():
        dtype = jnp.asarray(getattr(params, k)).dtype
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("error", RuntimeWarning)  # an overflow in the cast: 1e39 to float32
                cast[k] = jnp.asarray(v, dtype=dtype)
        except (TypeError, ValueError, RuntimeWarning):
            raise ValueError(
                f"{type(params).__name__}.{k}={v!r:.80} must be a number or an array of numbers within {dtype}'s range"
            ) from None
    return dataclasses.replace(params, **cast) if cast else params


@dataclasses.dataclass(frozen=True)
class Method:
    """A registered search method: its module's maths, and the protocol the base adds.

    Attributes:
      name: registry name.
      config: the Config class (``config(n=..., popsize=..., ...)``).
      default_params: ``default_params(config, **overrides) -> Params``.
      start: ``start(key, mean (n,), config, params) -> State`` for a validated mean.
      ask: ``ask(key, state, config, params) -> (samples (λ, n), state)``.
      update: ``update(state, samples (λ, n), told, config, params) -> (state, metrics)`` with
        samples and Params cast to the state's dtype and ``told`` a :class:`Fitness` or, for
        rollout methods, what ``prepare`` made of the record.
      center: ``center(state) -> (n,)``.
      evaluation: an :class:`Evaluation`.
      prepare: rollout methods only: ``prepare(record, config, dtype) -> told`` (validated
        and sanitised; its ``nonfinite`` field is reported).
      spread: optional ``spread(state) -> (n,)`` per-coordinate search scale (the ``tolx``
        stopping test).
      condition: optional ``condition(state) -> ()`` condition number of the search
        covariance (the ``max_condition`` stopping test).
    """

    name: str
    config: Callable[..., Any]
    default_params: Callable[..., PyTree]
    start: Callable[..., PyTree]
    ask: Callable[..., tuple[jax.Array, PyTree]]
    update: Callable[..., tuple[PyTree, Metrics]]
    center: Callable[[PyTree], jax.Array]
    evaluation: Evaluation = Evaluation.FITNESS
    prepare: Callable[..., Any] | None = None
    spread: Callable[[PyTree], jax.Array] | None = None
    condition: Callable[[PyTree], jax.Array] | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "evaluation", Evaluation(self.evaluation))
        if (self.evaluation is Evaluation.ROLLOUTS) != (self.prepare is not None):
            raise ValueError(f"method {self.name!r}: a rollout method needs prepare, a fitness method has none")

    def init(self, key: Key, mean: jax.Array, config: Any, params: PyTree) -> PyTree:
        """The initial State at ``mean`` (n,) (its float dtype is the state's).

        Raises:
          ValueError: ``mean`` not a finite (n,) array, a Params field of another shape than
            (), its default's or (n,), or the method's own checks of ``params``.
        """
        mean = _common.check_mean(mean, config.n)
        _check_param_shapes(self, config, params)
        return self.start(key, mean, config, params)

    def tell(
        self, state: PyTree, samples: jax.Array, evaluation: Any, config: Any, params: PyTree
    ) -> tuple[PyTree, Metrics]:
        """One update from the samples (λ, n) and their evaluation (costs (λ,) or a record).

        Non-finite costs rank worst (:func:`sanitize`); the samples need not come from ``ask``
        (repaired or injected samples are fine). Under ``jit`` a sample with a NaN/inf entry is
        told as the current centre with the worst cost, and an update that would leave a NaN/inf
        anywhere in the state is not taken (the state is kept): the parameters stay finite.

        Returns:
          (state with ``generation`` advanced, metrics of the method plus ``nonfinite`` (costs),
          ``nonfinite_samples`` (sample rows) and ``rejected`` (1: the update was not taken)).

        Raises:
          ValueError: samples not a real (λ, n) array or (when concrete) with a non-finite entry,
            fitness not a real (λ,) array (non-finite costs are fine), or a record of other sizes.
        """
        samples = _checks.real_array("samples", samples)
        check_samples(samples, config.popsize, config.n)
        # a concrete non-finite sample is refused here; under jit a method must mask it (CMA-ES
        # rejects the update), as a NaN/inf cost ranks worst
        _checks.check_finite("samples", samples)
        dtype = state.mean.dtype
        p = _common.float_params(params, dtype)
        samples = samples.astype(dtype)
        # a (traced) sample row with a NaN/inf entry: told as the current centre with the worst
        # cost, so that no method's maths sees it (counted as ``nonfinite_samples``)
        bad_rows = ~jnp.all(jnp.isfinite(samples), axis=-1)
        samples = jnp.where(bad_rows[:, None], self.center(state)[None, :].astype(dtype), samples)
        if self.prepare is None:  # a fitness method (__post_init__ pairs prepare with rollout methods)
            evaluation = _checks.real_array("fitness", evaluation)
            check_fitness(evaluation, config.popsize)
            raw = evaluation.astype(dtype)
            nonfinite = jnp.sum(~jnp.isfinite(raw)).astype(jnp.int32)
            raw = jnp.where(bad_rows, jnp.nan, raw)
            clean, _ = sanitize(raw)
            told = Fitness(raw=raw, clean=clean)
        else:
            told = self.prepare(evaluation, config, dtype)
            nonfinite = told.nonfinite
        new, metrics = self.update(state, samples, told, config, p)
        # the last guard: an update that still produced NaN/inf anywhere in the state is not
        # taken (the state before it is kept, metric ``rejected``), so a search's parameters
        # stay finite whatever the costs and samples were (CMA-ES also rejects on its own)
        ok = _all_finite(new)
        new = jax.tree.map(_keep_if_not(ok), new, state)
        rejected = jnp.maximum(jnp.asarray(metrics.get("rejected", 0), jnp.int32), (~ok).astype(jnp.int32))
        metrics = {**metrics, "nonfinite": nonfinite, "nonfinite_samples": jnp.sum(bad_rows).astype(jnp.int32)}
        return new.replace(generation=state.generation + 1), {**metrics, "rejected": rejected}


METHODS: Registry[Method] = Registry("search method")


def _keep_if_not(ok: jax.Array) -> Callable[[jax.Array, jax.Array], jax.Array]:
    """Per leaf: the fresh value where ``ok``, else the old; integer leaves (counters, never
    NaN) always take the fresh value, so a counter that is unbatched under ``vmap`` stays so
    (CMA-ES's lazy eigendecomposition branches on one with ``lax.cond``)."""

    def pick(fresh: jax.Array, old: jax.Array) -> jax.Array:
        if not jnp.issubdtype(jnp.asarray(fresh).dtype, jnp.inexact):
            return fresh
        return jnp.where(ok, fresh, old)

    return pick


def _all_finite(tree: PyTree) -> jax.Array:
    """() bool: every floating leaf of ``tree`` is finite."""
    checks = [
        jnp.all(jnp.isfinite(x)) for x in jax.tree.leaves(tree) if jnp.issubdtype(jnp.asarray(x).dtype, jnp.inexact)
    ]
    return jnp.all(jnp.stack(checks)) if checks else jnp.asarray(True)


def _check_param_shapes(method: Method, config: Any, params: PyTree) -> None:
    """``ValueError`` for a Params field whose shape is none of (), its default's and (n,) (a
    per-coordinate value): such a value would fail, or broadcast wrongly, deep in the maths."""
    reference = method.default_params(config)
    for name in field_names(params):
        shape, default = jnp.shape(getattr(params, name)), jnp.shape(getattr(reference, name))
        if shape not in ((), default, (config.n,)):
            raise ValueError(
                f"{method.name} params.{name} has shape {shape}; allowed: (), {default} or (n={config.n},)"
            )


def register(method: Method) -> Method:
    return METHODS.register(method.name, method)


@pytree_dataclass
class SearchResult:
    """What a driver returns.

    Attributes:
      state: the method's final State.
      best_x: (n,) best evaluated (repaired) sample; best_f: () its cost.
      metrics: dict of (G,) per-generation metrics (the method's, plus ``best_f``,
        ``mean_f``, ``nonfinite``, ``evaluations``).
    """

    state: PyTree
    best_x: jax.Array
    best_f: jax.Array
    metrics: Metrics


@pytree_dataclass
class SearchCarry:
    """What a search carries from one generation to the next.

    Attributes:
      state: the method's State.
      best_x: (n,) best evaluated sample so far (repaired into the bounds).
      best_f: () its cost (minimisation sign; +inf before the first generation).
      evaluations: int32 () samples evaluated so far.
    """

    state: PyTree
    best_x: jax.Array
    best_f: jax.Array
    evaluations: jax.Array
    stop: stop_rules.StopState | None = None


def start(
    key: Key,
    method: Method,
    mean: jax.Array,
    config: Any,
    params: PyTree,
    stopping: stop_rules.Stopping | None = None,
) -> SearchCarry:
    """The :class:`SearchCarry` before the first generation (``method.init`` at ``mean`` (n,));
    with ``stopping``, it also carries the stopping rules' record."""
    mean = jnp.asarray(mean)
    mean = jnp.asarray(mean, dtype=mean.dtype)  # not weakly typed: the carry keeps its type, no recompiles
    if stopping is not None:
        stop_rules.check(stopping, method)
    return SearchCarry(
        state=method.init(key, mean, config, params),
        best_x=mean,
        best_f=jnp.asarray(jnp.inf, mean.dtype),
        evaluations=jnp.zeros((), jnp.int32),
        stop=None if stopping is None else stop_rules.init(stopping, config, mean.dtype),
    )


def generation(
    key: Key,
    method: Method,
    evaluate: Callable[[Key, jax.Array], Any],
    config: Any,
    params: PyTree,
    carry: SearchCarry,
    *,
    bounds: Bounds | None = None,
    maximize: bool = False,
    has_aux: bool = False,
    stopping: stop_rules.Stopping | None = None,
) -> tuple[SearchCarry, Metrics] | tuple[SearchCarry, Metrics, Any]:
    """One generation: ask → repair → evaluate → tell, and the best-so-far record.

    Jit it (``method``, ``evaluate``, ``config``, ``bounds``, ``maximize``, ``stopping``
    static) for one compiled call per generation, vmap it over the carries of independent
    trials, or scan it (:func:`run`). Arguments as in :func:`run`.

    With ``has_aux=True``, ``evaluate`` returns ``(result, aux)`` and the generation returns
    ``aux`` as a third output (e.g. the rollouts, to learn a model from them).

    With ``stopping`` (the carry must come from :func:`start` with the same rules), a carry
    that has stopped is returned unchanged (the generation's work is discarded), and the
    metrics add ``stopped`` and ``stop_reason``.

    Returns:
      (next carry, metrics[, aux]): the method's metrics plus ``best_f``, ``mean_f`` (sign of the
      objective), ``nonfinite`` and ``evaluations``.
    """
    sign = -1.0 if maximize else 1.0
    ask_key, eval_key = jax.random.split(key)
    samples, state = method.ask(ask_key, carry.state, config, params)
    evaluated, told, penalty = repair(bounds, samples)
    result = evaluate(eval_key, evaluated)
    if has_aux:
        result, aux = result
    if method.evaluation is Evaluation.FITNESS:
        cost = sign * result + penalty
        clean, nonfinite = sanitize(cost)
        evaluation = cost
    else:
        cost = sign * result.cost + penalty
        clean, nonfinite = sanitize(cost)
        evaluation = result.replace(cost=cost)
    state, metrics = method.tell(state, told, evaluation, config, params)
    i = jnp.argmin(clean)
    better = clean[i] < carry.best_f
    best_x = jnp.where(better, evaluated[i], carry.best_x)
    best_f = jnp.where(better, clean[i], carry.best_f)
    evaluations = carry.evaluations + samples.shape[0]
    metrics = dict(metrics)
    metrics.update(best_f=sign * best_f, mean_f=sign * jnp.mean(clean), nonfinite=nonfinite, evaluations=evaluations)
    new = SearchCarry(state=state, best_x=best_x, best_f=best_f, evaluations=evaluations, stop=carry.stop)
    if stopping is not None:
        stop = _stop_record(carry)
        record = stop_rules.update(stopping, method, stop, state, clean, better, best_f, evaluations, sign)
        new = dataclasses.replace(new, stop=record)
        frozen = stop.stopped
        new = jax.tree.map(lambda old, fresh: jnp.where(frozen, old, fresh), carry, new)
        metrics.update(
            best_f=sign * new.best_f,
            evaluations=new.evaluations,
            stopped=new.stop.stopped.astype(jnp.int32),
            stop_reason=new.stop.reason,
        )
    return (new, metrics, aux) if has_aux else (new, metrics)


def _stop_record(carry: SearchCarry) -> stop_rules.StopState:
    """The stopping rules' record of a carry, which :func:`start` made with ``stopping``."""
    if carry.stop is None:
        raise ValueError("stopping rules need a carry from start(..., stopping=...)")
    return carry.stop


def run(
    key: Key,
    method: Method,
    evaluate: Callable[[Key, jax.Array], Any],
    mean: jax.Array,
    config: Any,
    params: PyTree,
    n_generations: int,
    *,
    bounds: Bounds | None = None,
    maximize: bool = False,
    stopping: stop_rules.Stopping | None = None,
) -> SearchResult:
    """Run ``n_generations`` of ask → repair → evaluate → tell in one ``lax.scan``.

    Args:
      key: PRNG key of the whole run.
      method: a :class:`Method` (e.g. ``METHODS.get("cmaes")``).
      evaluate: ``evaluate(key, samples (λ, n)) -> fitness (λ,)`` (cost, or reward with
        ``maximize=True``) for fitness methods; for rollout methods whatever their ``tell``
        consumes, with its ``cost`` field (λ,) used for the best-so-far record.
      mean: (n,) initial mean / parameters.
      config, params: the method's Config and Params.
      n_generations: static number of generations G (the most, with ``stopping``).
      bounds: optional :class:`Bounds`.
      maximize: treat the objective as a reward (negated into a cost).
      stopping: optional :class:`~mpjax.search.stopping.Stopping` rules; after a stop the
        remaining generations leave the result unchanged (metrics ``stopped``/``stop_reason``
        say when and why).

    Returns:
      :class:`SearchResult`.
    """
    if not isinstance(n_generations, int | np.integer) or n_generations < 1:
        raise ValueError(f"n_generations={n_generations!r} must be a positive integer")
    sign = -1.0 if maximize else 1.0
    init_key, loop_key = jax.random.split(key)
    carry0 = start(init_key, method, mean, config, params, stopping)

    def step(carry, key):
        return generation(
            key, method, evaluate, config, params, carry, bounds=bounds, maximize=maximize, stopping=stopping
        )

    carry, metrics = jax.lax.scan(step, carry0, jax.random.split(loop_key, n_generations))
    return SearchResult(state=carry.state, best_x=carry.best_x, best_f=sign * carry.best_f, metrics=metrics)


def _method_and_params(method: Method | str, config: Any, params: PyTree | None) -> tuple[Method, PyTree]:
    method = METHODS.get(method) if isinstance(method, str) else method
    if method.evaluation is not Evaluation.FITNESS:
        raise ValueError(f"this driver needs a fitness method; {method.name!r} learns from rollouts (use run)")
    return method, method.default_params(config) if params is None else params


def minimize(
    key: Key,
    method: Method | str,
    objective: Callable[[jax.Array], jax.Array],
    mean: jax.Array,
    config: Any,
    params: PyTree | None = None,
    n_generations: int = 100,
    *,
    bounds: Bounds | None = None,
    maximize: bool = False,
    batched: bool = False,
    stopping: stop_rules.Stopping | None = None,
) -> SearchResult:
    """Minimise (or maximise) a deterministic objective with a fitness method, in one scan.

    Args:
      method: a :class:`Method` or its registered name.
      objective: ``f(x (n,)) -> ()`` (vmapped over the population), or with ``batched=True``
        ``f(X (λ, n)) -> (λ,)``.
      params: the method's Params; default ``method.default_params(config)``.
      stopping: optional stopping rules (as in :func:`run`).

    Returns:
      :class:`SearchResult` (jit it, or vmap it over keys for independent runs).
    """
    method, params = _method_and_params(method, config, params)
    f = objective if batched else jax.vmap(objective)
    return run(
        key,
        method,
        lambda key, x: f(x),
        mean,
        config,
        params,
        n_generations,
        bounds=bounds,
        maximize=maximize,
        stopping=stopping,
    )


@pytree_dataclass
class TargetResult:
    """What :func:`run_to_target` returns.

    Attributes:
      reached: () bool, whether the best objective value reached ``target_f``.
      evaluations: () int32 samples evaluated until then (all of them if not reached).
      generations: () int32 generations run.
      best_x: (n,) best evaluated sample; best_f: () its objective value (objective's sign).
      stop_reason: () int32 index into :data:`mpjax.search.stopping.REASONS`.
      state: the method's final State.
    """

    reached: jax.Array
    evaluations: jax.Array
    generations: jax.Array
    best_x: jax.Array
    best_f: jax.Array
    stop_reason: jax.Array
    state: PyTree


def run_to_target(
    key: Key,
    method: Method | str,
    objective: Callable[[jax.Array], jax.Array],
    mean: jax.Array,
    config: Any,
    target_f: float,
    params: PyTree | None = None,
    *,
    max_generations: int = 1000,
    bounds: Bounds | None = None,
    maximize: bool = False,
    batched: bool = False,
    stopping: stop_rules.Stopping | None = None,
) -> TargetResult:
    """Run a fitness method until its best objective value reaches ``target_f`` (or another
    stopping rule fires, or ``max_generations`` pass), in one ``lax.while_loop``.

    The measure of "evaluations to reach f" that benchmarks compare (pycma's, evosax's):
    generations after the stop are not computed. Arguments as in :func:`minimize`;
    ``stopping`` adds further rules (its ``target_f`` is replaced by this one).

    Returns:
      :class:`TargetResult` (jit it, or vmap it over keys for a distribution of run lengths).
    """
    if not isinstance(max_generations, int | np.integer) or max_generations < 1:
        raise ValueError(f"max_generations={max_generations!r} must be a positive integer")
    method, params = _method_and_params(method, config, params)
    rules = dataclasses.replace(stopping or stop_rules.Stopping(), target_f=float(target_f))
    f = objective if batched else jax.vmap(objective)
    sign = -1.0 if maximize else 1.0
    init_key, loop_key = jax.random.split(key)
    carry0 = start(init_key, method, mean, config, params, rules)

    def cond(loop):
        g, carry = loop
        return (g < max_generations) & ~carry.stop.stopped

    def body(loop):
        g, carry = loop
        carry, _ = generation(
            jax.random.fold_in(loop_key, g),
            method,
            lambda k, x: f(x),
            config,
            params,
            carry,
            bounds=bounds,
            maximize=maximize,
            stopping=rules,
        )
        return g + 1, carry

    g, carry = jax.lax.while_loop(cond, body, (jnp.zeros((), jnp.int32), carry0))
    stop = _stop_record(carry)
    return TargetResult(
        reached=stop.reason == stop_rules.REASONS.index("target_f"),
        evaluations=carry.evaluations,
        generations=g,
        best_x=carry.best_x,
        best_f=sign * carry.best_f,
        stop_reason=stop.reason,
        state=carry.state,
    )
