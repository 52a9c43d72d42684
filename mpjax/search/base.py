"""The policy-search protocol: ask/tell methods, box bounds, fitness hygiene, one-scan drivers.

Every method of :mod:`mpjax.search` is a module with a frozen ``Config`` (static sizes and
switches), a ``Params`` pytree of hyperparameters (``default_params(config)``; vmappable
and differentiable) and a ``State`` pytree of iterates, and four pure functions:

    init(key, mean, config, params)            -> State
    ask(key, state, config, params)            -> (samples (λ, n), State)
    tell(state, samples, evaluation, config, params) -> (State, Metrics)
    center(state)                              -> (n,) the current solution estimate

``evaluation`` is what the method learns from: for the episode-based methods (CMA-ES,
CEM, PGPE, finite differences, RWR) the fitness (λ,) of the samples; for the step-based
methods (REINFORCE, eNAC, PoWER, PI²) a record of the rollouts (their per-step exploration
noise and rewards, see :mod:`mpjax.search.step_based`). A method is registered as a
:class:`Method` in :data:`METHODS`, and the drivers :func:`minimize` / :func:`run` run a whole
search — ask → repair into the bounds → evaluate → tell — as one ``lax.scan``; ``jax.vmap``
over the key (and mean, params) gives many independent runs in one call.

Conventions (**chosen**, one for the whole project):

* **Cost is minimised.** ``maximize=True`` in the drivers negates a reward-valued objective
  (the thesis writes rewards; VIP needs costs, cost = −reward). Fitness as seen by ``tell`` is
  always a cost.
* **Non-finite fitness is worst.** :func:`sanitize` replaces NaN/±inf costs by the worst
  finite cost of the generation plus one (or 0 when none is finite), so ranks and weighted
  averages stay finite; the count is reported as metric ``nonfinite``.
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
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from mpjax._registry import Registry
from mpjax._struct import pytree_dataclass, static_field
from mpjax.types import Key, Metrics, PyTree

BOUND_MODES = ("clip", "penalty", "reflect")


@pytree_dataclass
class Bounds:
    """A box [low, high] (each (n,)) and how samples outside it are handled (module docstring)."""

    low: jax.Array
    high: jax.Array
    mode: str = static_field(default="clip")
    penalty_weight: float = static_field(default=1e3)


def make_bounds(low, high, mode: str = "clip", penalty_weight: float = 1e3, n: int | None = None) -> Bounds:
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


def check_sigma(sigma, name: str = "sigma0") -> None:
    """Raise ``ValueError`` for a concrete step size that is not positive and finite."""
    if isinstance(sigma, jax.core.Tracer):
        return
    value = np.asarray(sigma)
    if not (np.all(np.isfinite(value)) and np.all(value > 0)):
        raise ValueError(f"{name}={value!r} must be positive and finite")


@dataclasses.dataclass(frozen=True)
class Method:
    """A registered search method: its module's functions and config/params constructors."""

    name: str
    config: Callable[..., Any]  # Config(n=..., popsize=..., ...)
    default_params: Callable[[Any], PyTree]
    init: Callable[..., PyTree]
    ask: Callable[..., tuple[jax.Array, PyTree]]
    tell: Callable[..., tuple[PyTree, Metrics]]
    center: Callable[[PyTree], jax.Array]
    evaluation: str = "fitness"  # "fitness" (λ,) or "rollouts" (a step-based record)


METHODS: Registry[Method] = Registry("search method")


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


def start(method: Method, key: Key, mean: jax.Array, config: Any, params: PyTree) -> SearchCarry:
    """The :class:`SearchCarry` before the first generation (``method.init`` at ``mean`` (n,))."""
    mean = jnp.asarray(mean)
    mean = jnp.asarray(mean, dtype=mean.dtype)  # not weakly typed: the carry keeps its type, no recompiles
    return SearchCarry(
        state=method.init(key, mean, config, params),
        best_x=mean,
        best_f=jnp.asarray(jnp.inf, mean.dtype),
        evaluations=jnp.zeros((), jnp.int32),
    )


def generation(
    method: Method,
    evaluate: Callable[[Key, jax.Array], Any],
    config: Any,
    params: PyTree,
    carry: SearchCarry,
    key: Key,
    *,
    bounds: Bounds | None = None,
    maximize: bool = False,
    has_aux: bool = False,
) -> tuple[SearchCarry, Metrics] | tuple[SearchCarry, Metrics, Any]:
    """One generation: ask → repair → evaluate → tell, and the best-so-far record.

    Jit it (``method``, ``evaluate``, ``config``, ``bounds``, ``maximize`` static) for one
    compiled call per generation, vmap it over the carries of independent trials, or scan it
    (:func:`run`). Arguments as in :func:`run`.

    With ``has_aux=True``, ``evaluate`` returns ``(result, aux)`` and the generation returns
    ``aux`` as a third output (e.g. the rollouts, to learn a model from them).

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
    if method.evaluation == "fitness":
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
    carry = SearchCarry(state=state, best_x=best_x, best_f=best_f, evaluations=evaluations)
    return (carry, metrics, aux) if has_aux else (carry, metrics)


def run(
    method: Method,
    evaluate: Callable[[Key, jax.Array], Any],
    key: Key,
    mean: jax.Array,
    config: Any,
    params: PyTree,
    n_generations: int,
    *,
    bounds: Bounds | None = None,
    maximize: bool = False,
) -> SearchResult:
    """Run ``n_generations`` of ask → repair → evaluate → tell in one ``lax.scan``.

    Args:
      method: a :class:`Method` (e.g. ``METHODS.get("cmaes")``).
      evaluate: ``evaluate(key, samples (λ, n)) -> fitness (λ,)`` (cost, or reward with
        ``maximize=True``) for fitness methods; for rollout methods whatever their ``tell``
        consumes, with its ``cost`` field (λ,) used for the best-so-far record.
      key: PRNG key of the whole run.
      mean: (n,) initial mean / parameters.
      config, params: the method's Config and Params.
      n_generations: static number of generations G.
      bounds: optional :class:`Bounds`.
      maximize: treat the objective as a reward (negated into a cost).

    Returns:
      :class:`SearchResult`.
    """
    if not isinstance(n_generations, int | np.integer) or n_generations < 1:
        raise ValueError(f"n_generations={n_generations!r} must be a positive integer")
    sign = -1.0 if maximize else 1.0
    init_key, loop_key = jax.random.split(key)
    carry0 = start(method, init_key, mean, config, params)

    def step(carry, key):
        return generation(method, evaluate, config, params, carry, key, bounds=bounds, maximize=maximize)

    carry, metrics = jax.lax.scan(step, carry0, jax.random.split(loop_key, n_generations))
    return SearchResult(state=carry.state, best_x=carry.best_x, best_f=sign * carry.best_f, metrics=metrics)


def minimize(
    method: Method | str,
    objective: Callable[[jax.Array], jax.Array],
    key: Key,
    mean: jax.Array,
    config: Any,
    params: PyTree | None = None,
    n_generations: int = 100,
    *,
    bounds: Bounds | None = None,
    maximize: bool = False,
    batched: bool = False,
) -> SearchResult:
    """Minimise (or maximise) a deterministic objective with a fitness method, in one scan.

    Args:
      method: a :class:`Method` or its registered name.
      objective: ``f(x (n,)) -> ()`` (vmapped over the population), or with ``batched=True``
        ``f(X (λ, n)) -> (λ,)``.
      params: the method's Params; default ``method.default_params(config)``.

    Returns:
      :class:`SearchResult` (jit it, or vmap it over keys for independent runs).
    """
    method = METHODS.get(method) if isinstance(method, str) else method
    if method.evaluation != "fitness":
        raise ValueError(f"minimize needs a fitness method; {method.name!r} learns from rollouts (use run)")
    params = method.default_params(config) if params is None else params
    f = objective if batched else jax.vmap(objective)
    return run(method, lambda key, x: f(x), key, mean, config, params, n_generations, bounds=bounds, maximize=maximize)
