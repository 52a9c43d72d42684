"""Shared pieces of the continuum-armed bandit baselines :mod:`~mpjax.grasping.ucbc`,
:mod:`~mpjax.grasping.cab1` and :mod:`~mpjax.grasping.zooming`.

Private to :mod:`mpjax.grasping`; the learners' modules document what they use from here.

Notation:
  t                  pulls so far (of the current phase for CAB1 and Zooming)
  n_j, S_j           pulls and reward sum of arm j;  μ_j = S_j / n_j
  UCB1 index         μ_j + √(c ln t / n_j), +∞ for n_j = 0;  c = 2 in Auer et al. (2002)   (U1)
  L_k = L_0 2^k      length of phase k (doubling trick), k = 0, 1, …

* ``check_*``: Python-time validation that raises ``ValueError`` naming the argument (DESIGN.md
  rule 8); checks of array values run only where the value is concrete
  (:func:`mpjax._checks.concrete`).
* :func:`action` and :func:`reward` check ``tell``'s arguments (an action (1,), a reward ());
  :func:`sanitise` records a non-finite reward as 0, the worst reward of the [0, 1] benchmark.
* :func:`random_argmax` breaks ties of the index (e.g. unplayed arms, index +∞) uniformly at
  random with ``ask``'s key.

References:
  P. Auer, N. Cesa-Bianchi, P. Fischer (2002). Finite-time analysis of the multiarmed bandit
    problem. Machine Learning 47, 235–256 (UCB1).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol, TypeVar

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike, DTypeLike

from mpjax._checks import concrete
from mpjax.types import Key

T = TypeVar("T")


# What the helpers below read of the learners' (frozen) Params and State: read-only attributes.
class Box(Protocol):
    """Params with an arm interval [low, high]."""

    @property
    def low(self) -> jax.Array: ...
    @property
    def high(self) -> jax.Array: ...


class PhasedParams(Box, Protocol):
    """Params of a phased learner (CAB1, Zooming): the arm interval and L_0 () int32."""

    @property
    def first_phase(self) -> jax.Array: ...


class PhasedState(Protocol):
    """State of a phased learner: per-arm ``counts``/``sums`` and the pull and phase counters."""

    @property
    def counts(self) -> jax.Array: ...
    @property
    def sums(self) -> jax.Array: ...
    @property
    def t(self) -> jax.Array: ...
    @property
    def phase(self) -> jax.Array: ...
    @property
    def phase_t(self) -> jax.Array: ...
    @property
    def nonfinite(self) -> jax.Array: ...


# ---------------------------------------------------------------------------------------
# validation


def check_int(name: str, value: Any, minimum: int) -> None:
    """``ValueError`` unless ``value`` is an integer (not a bool) >= ``minimum``."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < minimum:
        raise ValueError(f"{name}={value!r} must be an integer >= {minimum}")


def check_positive(name: str, value: ArrayLike) -> None:
    """``ValueError`` for a concrete value that is not > 0 everywhere."""
    v = concrete(value)
    if v is not None and not np.all(v > 0):
        raise ValueError(f"{name}={v.tolist()!r} must be > 0")


def check_box(owner: str, low: ArrayLike, high: ArrayLike) -> None:
    """``ValueError`` for a concrete arm interval without low < high."""
    lo, hi = concrete(low), concrete(high)
    if lo is not None and hi is not None and not np.all(lo < hi):
        raise ValueError(f"{owner}: low={lo.tolist()!r} must be < high={hi.tolist()!r}")


def check_phase(owner: str, value: ArrayLike) -> None:
    """``ValueError`` for a concrete first phase length L_0 < 2."""
    if concrete(value) is not None and not np.all(np.asarray(value) >= 2):
        raise ValueError(
            f"{owner}.first_phase={np.asarray(value).tolist()!r} must be >= 2 (a phase of L pulls uses ln L)"
        )


def action(action: Any) -> jax.Array:
    """The arm x () of an action (1,), or ``ValueError``."""
    shape = getattr(action, "shape", None)
    if shape != (1,):
        raise ValueError(f"action must have shape (1,); got {shape if shape is not None else type(action).__name__}")
    if not jnp.issubdtype(action.dtype, jnp.floating):
        raise ValueError(f"action must be floating point; got {action.dtype}")
    return action[0]


def reward(reward: ArrayLike) -> jax.Array:
    """The reward as a () array, or ``ValueError``."""
    shape = jnp.shape(reward)
    if shape != ():
        raise ValueError(f"reward must be a scalar (); got shape {shape}")
    return jnp.asarray(reward)


# ---------------------------------------------------------------------------------------
# construction


def make_params(
    cls: Callable[..., T],
    owner: str,
    low: ArrayLike,
    high: ArrayLike,
    dtype: DTypeLike,
    first_phase: ArrayLike | None = None,
    **positive: ArrayLike,
) -> T:
    """``cls(**positive, first_phase=…, low=…, high=…)``, checked: every ``positive`` constant
    > 0 (cast to ``dtype``), ``first_phase`` L_0 >= 2 (int32; omitted when None) and low < high."""
    for name, value in positive.items():
        check_positive(f"{owner}.{name}", value)
    if first_phase is not None:
        check_phase(owner, first_phase)
    check_box(owner, low, high)
    c = lambda v: jnp.asarray(v, dtype)  # noqa: E731
    phase = {} if first_phase is None else {"first_phase": jnp.asarray(first_phase, jnp.int32)}
    return cls(**{name: c(value) for name, value in positive.items()}, **phase, low=c(low), high=c(high))


def init_phase(owner: str, capacity: int, params: PhasedParams) -> dict:
    """The fields of a phased learner (CAB1, Zooming) before its first pull: phase 0, no pulls.

    Returns:
      ``counts`` (capacity,) int32 and ``sums`` (capacity,) zeros, ``t``, ``phase``, ``phase_t``
      and ``nonfinite`` () int32 zeros, after checking ``params`` (low < high, L_0 >= 2).
    """
    check_box(owner, params.low, params.high)
    check_phase(owner, params.first_phase)
    dtype = jnp.asarray(params.low).dtype
    zero = jnp.zeros((), jnp.int32)
    return {
        "counts": jnp.zeros((capacity,), jnp.int32),
        "sums": jnp.zeros((capacity,), dtype),
        "t": zero,
        "phase": zero,
        "phase_t": zero,
        "nonfinite": zero,
    }


# ---------------------------------------------------------------------------------------
# numerics


def sanitise(reward: jax.Array, dtype: DTypeLike) -> tuple[jax.Array, jax.Array]:
    """(reward with non-finite → 0 (worst), 1 if it was non-finite) — NaN/inf never enter the means."""
    bad = ~jnp.isfinite(reward)
    return jnp.where(bad, 0.0, reward).astype(dtype), bad.astype(jnp.int32)


def random_argmax(key: Key, values: jax.Array, mask: jax.Array) -> jax.Array:
    """Index of the largest masked value, ties (including +∞ ties) broken uniformly at random."""
    v = jnp.where(mask, values, -jnp.inf)
    best = (v == jnp.max(v)) & mask
    return jnp.argmax(jnp.where(best, jax.random.gumbel(key, v.shape, jnp.float32), -jnp.inf))


def ucb1(sums: jax.Array, counts: jax.Array, t: jax.Array, exploration: jax.Array | float) -> jax.Array:
    """UCB1 indices (U1): μ_j + √(c ln t / n_j), +∞ where n_j = 0 (Auer et al. 2002, Fig. 1)."""
    n = jnp.maximum(counts, 1).astype(sums.dtype)
    log_t = jnp.log(jnp.maximum(t, 1).astype(sums.dtype))
    return jnp.where(counts > 0, sums / n + jnp.sqrt(exploration * log_t / n), jnp.inf)  # Eq. U1


def unit(params: Box, x: jax.Array) -> jax.Array:
    """x mapped to [0, 1] of the arm box."""
    return (x - params.low) / (params.high - params.low)


def phase_length(first_phase: jax.Array, phase: jax.Array) -> jax.Array:
    """L_k = L_0 2^k, the length of phase k (doubling trick)."""
    return first_phase * jnp.left_shift(jnp.ones((), jnp.int32), phase)


def credit_phase(
    params: PhasedParams, state: PhasedState, arm: jax.Array, r: jax.Array, bad: jax.Array
) -> tuple[jax.Array, dict]:
    """Credit reward ``r`` to ``arm`` and count the pull; at the end of a phase (phase_t = L_k,
    the doubling trick) clear the counts and sums and start phase k + 1.

    Returns:
      ``(done () bool, fields)``: whether the phase ended, and the new ``counts``, ``sums``,
      ``t``, ``phase``, ``phase_t`` and ``nonfinite`` (``bad`` added) for ``state.replace``.
    """
    counts, sums = state.counts.at[arm].add(1), state.sums.at[arm].add(r)
    phase_t = state.phase_t + 1
    done = phase_t >= phase_length(params.first_phase, state.phase)  # doubling trick: restart
    return done, {
        "counts": jnp.where(done, 0, counts),
        "sums": jnp.where(done, 0.0, sums).astype(sums.dtype),
        "t": state.t + 1,
        "phase": state.phase + done.astype(jnp.int32),
        "phase_t": jnp.where(done, 0, phase_t),
        "nonfinite": state.nonfinite + bad,
    }
