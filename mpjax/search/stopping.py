"""Stopping rules of a search (pycma's termination tests), jittable.

A search driver (:func:`mpjax.search.base.run`, :func:`~mpjax.search.base.minimize`,
:func:`~mpjax.search.base.run_to_target`) given a :class:`Stopping` carries a
:class:`StopState` and tests, after every generation g, in this order (the first that
fires is the reason; a stopped search keeps its carry frozen):

  ``max_evaluations``  evaluations so far ≥ max_evaluations
  ``target_f``         best cost so far ≤ target (in the objective's sign: ≥ for maximize)
  ``tolfun``           the range of the per-generation best costs of the last W generations
                       and of all costs of generation g is < tolfun (pycma ``tolfun``; W =
                       10 + ⌈30 n / λ⌉, pycma's history length, unless ``tolfun_window``)
  ``tolx``             every coordinate's search scale (``Method.spread``: CMA-ES
                       σ · max(|p_c|, √diag C), pycma ``tolx``; Gaussian methods √diag Σ;
                       PGPE σ) is < tolx
  ``tolstagnation``    the best cost so far has not improved for ``tolstagnation``
                       generations
  ``max_condition``    the condition number of the search covariance (``Method.condition``)
                       exceeds max_condition (pycma ``tolconditioncov``, default 1e14 there)
  ``tolflatfitness``   the last ``tolflatfitness`` generations each had a flat fitness: the
                       best cost equal to the ⌈0.1 + λ/4⌉-th best (0-based; pycma
                       ``tolflatfitness``, default 1 there). CMA-ES raises σ on each flat
                       generation (:mod:`mpjax.search.cmaes`), so on a plateau without this
                       test σ grows until the samples leave it (or σ reaches its clip)

The reason is reported as metric ``stop_reason`` (an index into :data:`REASONS`, 0 while
running) and ``stopped`` (0/1).

**Chosen** where this departs from pycma: ``tolstagnation`` counts generations without an
improvement of the best-so-far cost (pycma compares medians of the first and last fifth of
the best and median fitness histories over its window); ``tolfun`` needs a full window of W
generations before it can fire (pycma needs ``countiter`` > W likewise).

References: N. Hansen, pycma ``cma.evolution_strategy._CMAStopDict`` and
``CMAOptions`` (tolfun, tolx, tolstagnation, tolconditioncov, maxfevals).
"""

from __future__ import annotations

import math
from typing import Any

import jax
import jax.numpy as jnp
from jax.typing import DTypeLike

from mpjax._checks import check_float, check_int
from mpjax._struct import config_dataclass, pytree_dataclass

REASONS = (
    "running",
    "max_evaluations",
    "target_f",
    "tolfun",
    "tolx",
    "tolstagnation",
    "max_condition",
    "tolflatfitness",
)


@config_dataclass
class Stopping:
    """Which stopping tests run (None: off). See the module docstring for each test.

    Attributes:
      max_evaluations: stop once this many samples were evaluated (≥ 1).
      target_f: stop once the best objective value reaches this (objective's sign).
      tolfun: > 0; tolfun_window: W (≥ 1), None for pycma's 10 + ⌈30 n / λ⌉.
      tolx: > 0; needs a method with ``spread``.
      tolstagnation: generations without improvement (≥ 1).
      max_condition: > 1; needs a method with ``condition``.
      tolflatfitness: consecutive flat-fitness generations (≥ 1).
    """

    max_evaluations: int | None = None
    target_f: float | None = None
    tolfun: float | None = None
    tolfun_window: int | None = None
    tolx: float | None = None
    tolstagnation: int | None = None
    max_condition: float | None = None
    tolflatfitness: int | None = None

    def __post_init__(self) -> None:
        if self.max_evaluations is not None:
            check_int("Stopping.max_evaluations", self.max_evaluations, 1)
        if self.target_f is not None:
            check_float("Stopping.target_f", self.target_f, -math.inf)
        if self.tolfun is not None:
            check_float("Stopping.tolfun", self.tolfun, 0.0)
        if self.tolfun_window is not None:
            check_int("Stopping.tolfun_window", self.tolfun_window, 1)
        if self.tolx is not None:
            check_float("Stopping.tolx", self.tolx, 0.0)
        if self.tolstagnation is not None:
            check_int("Stopping.tolstagnation", self.tolstagnation, 1)
        if self.max_condition is not None:
            check_float("Stopping.max_condition", self.max_condition, 1.0)
        if self.tolflatfitness is not None:
            check_int("Stopping.tolflatfitness", self.tolflatfitness, 1)


@pytree_dataclass
class StopState:
    """What the stopping tests carry.

    Attributes:
      history: (W,) per-generation best costs of the last W generations (ring buffer).
      filled: () int32 generations recorded (saturates at W).
      since_improvement: () int32 generations since the best-so-far cost improved.
      flat_run: () int32 consecutive flat-fitness generations up to the last one.
      stopped: () bool.
      reason: () int32 index into :data:`REASONS`.
    """

    history: jax.Array
    filled: jax.Array
    since_improvement: jax.Array
    flat_run: jax.Array
    stopped: jax.Array
    reason: jax.Array


def flat_fitness(ranked: jax.Array) -> jax.Array:
    """() bool: the best cost equals the ⌈0.1 + λ/4⌉-th best (0-based; Hansen's cmaes.m, pycma).

    Args:
      ranked: (λ,) the generation's sanitised costs in ascending order.
    """
    lam = ranked.shape[0]
    return ranked[0] == ranked[min(math.ceil(0.1 + lam / 4), lam - 1)]


def window(stopping: Stopping, config: Any) -> int:
    """W, the ``tolfun`` history length for a method config with ``n`` and ``popsize``."""
    if stopping.tolfun_window is not None:
        return stopping.tolfun_window
    return 10 + math.ceil(30 * config.n / config.popsize)


def check(stopping: Stopping, method: Any) -> None:
    """``ValueError`` when a test needs what ``method`` does not provide."""
    if not isinstance(stopping, Stopping):
        raise ValueError(f"stopping={stopping!r} must be a mpjax.search.stopping.Stopping")
    if stopping.tolx is not None and method.spread is None:
        raise ValueError(f"Stopping.tolx needs a method with a search scale; {method.name!r} has none")
    if stopping.max_condition is not None and method.condition is None:
        raise ValueError(f"Stopping.max_condition needs a method with a covariance; {method.name!r} has none")


def init(stopping: Stopping, config: Any, dtype: DTypeLike) -> StopState:
    """The record before the first generation."""
    zero = jnp.zeros((), jnp.int32)
    return StopState(
        history=jnp.full((window(stopping, config) if stopping.tolfun is not None else 1,), jnp.inf, dtype),
        filled=zero,
        since_improvement=zero,
        flat_run=zero,
        stopped=jnp.zeros((), bool),
        reason=zero,
    )


def update(
    stopping: Stopping,
    method: Any,
    record: StopState,
    state: Any,
    clean: jax.Array,
    improved: jax.Array,
    best_f: jax.Array,
    evaluations: jax.Array,
    sign: float,
) -> StopState:
    """The record after a generation whose sanitised costs are ``clean`` (λ,).

    Args:
      stopping, method: the tests and the method (for ``spread``/``condition``).
      record: the record before this generation.
      state: the method's State after the generation.
      clean: (λ,) this generation's sanitised costs (minimisation sign).
      improved: () bool, whether the best-so-far cost improved in this generation.
      best_f: () best cost so far (minimisation sign); evaluations: () int32 so far.
      sign: −1 for a maximised objective (``target_f`` is in the objective's sign), else 1.
    """
    size = record.history.shape[0]
    history = jnp.roll(record.history, 1).at[0].set(jnp.min(clean).astype(record.history.dtype))
    filled = jnp.minimum(record.filled + 1, size)
    since = jnp.where(improved, 0, record.since_improvement + 1)
    flat_run = jnp.where(flat_fitness(jnp.sort(clean)), record.flat_run + 1, 0)
    tests = []  # (fires () bool, reason index)
    if stopping.max_evaluations is not None:
        tests.append((evaluations >= stopping.max_evaluations, 1))
    if stopping.target_f is not None:
        tests.append((best_f <= sign * stopping.target_f, 2))
    if stopping.tolfun is not None:
        values = jnp.concatenate([history, clean.astype(history.dtype)])
        spread_f = jnp.max(values) - jnp.min(values)
        tests.append(((filled >= size) & (spread_f < stopping.tolfun), 3))
    if stopping.tolx is not None:
        tests.append((jnp.all(method.spread(state) < stopping.tolx), 4))
    if stopping.tolstagnation is not None:
        tests.append((since >= stopping.tolstagnation, 5))
    if stopping.max_condition is not None:
        tests.append((method.condition(state) > stopping.max_condition, 6))
    if stopping.tolflatfitness is not None:
        tests.append((flat_run >= stopping.tolflatfitness, 7))
    reason = jnp.zeros((), jnp.int32)
    for fires, index in reversed(tests):  # the first test in the documented order wins
        reason = jnp.where(fires, index, reason)
    return StopState(
        history=history,
        filled=filled,
        since_improvement=since,
        flat_run=flat_run,
        stopped=reason > 0,
        reason=reason,
    )
