"""Batch fitted Q-iteration (FQI) over a fixed-capacity transition set, for MDPs and SMDPs.

Notation (N transitions in a buffer of fixed capacity N, ds state size, da action size):

  H = {⟨s_i, a_i, r_i, s'_i, d_i⟩}_{1≤i≤N}   transitions; d_i the duration (1 for an MDP step;
                                              seconds or steps for an SMDP option / motion template)
  t_i ∈ {0, 1}     terminal flag: s'_i is absorbing, V(s'_i) = 0
  v_i ∈ {0, 1}     valid flag: row i of the buffer holds a transition (rows with v_i = 0 are ignored)
  φ_i              discount of transition i: γ^{d_i} (MDP; = γ for d_i = 1) or exp(−β d_i) (SMDP)
  Q̃_{k+1}(i) = r_i + φ_i (1 − t_i) V_k(s'_i)                         thesis Eq. 4.1 / Eq. 7.4
  V_k(s') = max_{a'} Q_k(s', a')                                      (the greedy / max operator)
  Q_{k+1} = Regress({[(s_i, a_i), Q̃_{k+1}(i)]}_{i: v_i = 1})          thesis Eq. 4.2

:func:`fitted_q_iteration` is generic in the regressor (``fit_q``) and in the max operator
(``greedy_value``: an exact max over a finite action set, a cross-entropy max, …). With JAX
regressors the L iterations run in one ``lax.scan`` (the whole run is jittable); with
``host=True`` a Python loop calls them on NumPy arrays (scikit-learn regressors, CE-Tree).

The SMDP form (thesis §7.3.1, Eq. 7.4) is the same iteration with φ_i = exp(−β d_i); the
footnote there relates it to a flat MDP of time step Δt by γ = exp(−β Δt), which is why
:func:`discount_factors` accepts either γ (per unit of duration) or β.

Buffer (:class:`Transitions`): arrays of a fixed capacity with a ``valid`` mask and an
insertion ``stamp`` (larger = newer; −1 in empty rows), so that data sets that grow from cycle
to cycle keep one shape and one compiled program. :func:`append` writes new rows into empty
rows first (lowest index first) and, once the buffer is full, over the oldest rows.

**Chosen** where the texts are silent:

* A non-finite greedy value V_k(s'_i) is treated as the worst value: it is replaced by the
  smallest finite V_k(s'_j) over the valid rows (0 if none is finite) and counted in the
  metrics (``n_nonfinite``).
* The iteration starts from V_0 = 0 (thesis Algorithm 1) unless ``init`` gives V_0(s'_i).
* Invalid rows get target 0 and are passed to ``fit_q`` with ``valid = False``; a regressor must
  ignore them (weight 0).

References: G. Neumann, PhD thesis (TU Graz 2012), Eqs. 2.2, 4.1, 4.2 and 7.4; D. Ernst,
P. Geurts, L. Wehenkel, "Tree-based batch mode reinforcement learning", JMLR 6 (2005);
M. Riedmiller, "Neural fitted Q iteration", ECML 2005.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jax.typing import ArrayLike, DTypeLike

from mpjax._checks import check_int, check_interval, check_nonnegative
from mpjax._struct import pytree_dataclass

__all__ = [
    "FQIResult",
    "Transitions",
    "append",
    "discount_factors",
    "drop_nonfinite",
    "empty_transitions",
    "fitted_q_iteration",
    "make_transitions",
    "n_valid",
    "targets",
]


@pytree_dataclass
class Transitions:
    """A fixed-capacity set of N transitions (N = ``s.shape[0]``, the capacity).

    Attributes:
      s: (N, ds) states s_i.
      a: (N, da) actions a_i.
      r: (N,) rewards r_i.
      s_next: (N, ds) successor states s'_i.
      duration: (N,) durations d_i (1 for ordinary MDP steps).
      terminal: (N,) bool, s'_i is absorbing (V(s'_i) = 0).
      valid: (N,) bool, row i holds a transition.
      stamp: (N,) int32 insertion counter (larger = newer; −1 in empty rows).
    """

    s: jax.Array
    a: jax.Array
    r: jax.Array
    s_next: jax.Array
    duration: jax.Array
    terminal: jax.Array
    valid: jax.Array
    stamp: jax.Array


@pytree_dataclass
class FQIResult:
    """The outcome of :func:`fitted_q_iteration`.

    Attributes:
      model: the last fitted Q model Q_L (whatever ``fit_q`` returns).
      v_next: (N,) V_L(s'_i) = greedy value of Q_L at the successor states (sanitised).
      q_targets: (N,) the targets Q̃_L(i) that Q_L was fitted to.
      metrics: dict of (L,) arrays per iteration: ``delta_v`` (mean |V_k(s') − V_{k−1}(s')| over
        valid rows), ``max_delta_v``, ``n_nonfinite`` (greedy values replaced as worst),
        ``n_dropped`` (rows with a NaN/inf entry left out: :func:`drop_nonfinite`).
    """

    model: Any
    v_next: jax.Array
    q_targets: jax.Array
    metrics: dict


# ---------------------------------------------------------------------------------------------
# Transition sets


def _shape(x) -> tuple:
    return tuple(np.shape(x))


def make_transitions(
    s: ArrayLike,
    a: ArrayLike,
    r: ArrayLike,
    s_next: ArrayLike,
    duration: ArrayLike | None = None,
    terminal: ArrayLike | None = None,
    valid: ArrayLike | None = None,
) -> Transitions:
    """Build a validated :class:`Transitions` from arrays (stamps 0 … N−1 in row order).

    Args:
      s: (N, ds) states.
      a: (N, da) actions.
      r: (N,) rewards.
      s_next: (N, ds) successor states.
      duration: optional (N,) durations d_i (default 1).
      terminal: optional (N,) bool (default False).
      valid: optional (N,) bool (default True).

    Returns:
      The transitions; floats in the result type of s, a, r, s_next (float32 for integers).

    Raises:
      ValueError: an array that is not 2-D / 1-D as listed, or whose length or width does
        not match ``s`` (the message names the argument).
    """
    ss = _shape(s)
    if len(ss) != 2 or ss[1] < 1:
        raise ValueError(f"s has shape {ss}; expected (N, ds) with ds ≥ 1")
    n, ds = ss
    aa = _shape(a)
    if len(aa) != 2 or aa[0] != n or aa[1] < 1:
        raise ValueError(f"a has shape {aa}; expected ({n}, da) with da ≥ 1, one row per row of s {ss}")
    if _shape(s_next) != (n, ds):
        raise ValueError(f"s_next has shape {_shape(s_next)}; expected {(n, ds)}, the shape of s")
    for name, value in (("r", r), ("duration", duration), ("terminal", terminal), ("valid", valid)):
        if value is not None and _shape(value) != (n,):
            raise ValueError(f"{name} has shape {_shape(value)}; expected ({n},), one entry per row of s {ss}")
    s, a, r, s_next = (jnp.asarray(v) for v in (s, a, r, s_next))
    dtype = jnp.result_type(s, a, r, s_next)
    if not jnp.issubdtype(dtype, jnp.floating):
        dtype = jnp.float32
    return Transitions(
        s=jnp.asarray(s, dtype),
        a=jnp.asarray(a, dtype),
        r=jnp.asarray(r, dtype),
        s_next=jnp.asarray(s_next, dtype),
        duration=jnp.ones((n,), dtype) if duration is None else jnp.asarray(duration, dtype),
        terminal=jnp.zeros((n,), bool) if terminal is None else jnp.asarray(terminal, bool),
        valid=jnp.ones((n,), bool) if valid is None else jnp.asarray(valid, bool),
        stamp=jnp.arange(n, dtype=jnp.int32),
    )


def empty_transitions(capacity: int, ds: int, da: int, dtype: DTypeLike = jnp.float32) -> Transitions:
    """An empty buffer of ``capacity`` rows (all ``valid = False``, stamps −1).

    Raises:
      ValueError: capacity, ds or da not an integer ≥ 1.
    """
    for name, value in (("capacity", capacity), ("ds", ds), ("da", da)):
        check_int(name, value, 1)
    return Transitions(
        s=jnp.zeros((capacity, ds), dtype),
        a=jnp.zeros((capacity, da), dtype),
        r=jnp.zeros((capacity,), dtype),
        s_next=jnp.zeros((capacity, ds), dtype),
        duration=jnp.ones((capacity,), dtype),
        terminal=jnp.zeros((capacity,), bool),
        valid=jnp.zeros((capacity,), bool),
        stamp=jnp.full((capacity,), -1, jnp.int32),
    )


def drop_nonfinite(transitions: Transitions) -> tuple[Transitions, jax.Array]:
    """The transitions with every row holding a NaN/inf (state, action, reward, duration, or a
    non-terminal successor) marked invalid and its entries zeroed, and () int32 how many valid
    rows were dropped. What :func:`fitted_q_iteration` and LAWER's fit learn from: one NaN
    reward (a simulation that blew up) made every value NaN, and a NaN successor made the
    targets of its neighbours pessimistic through the worst-value replacement."""
    t = transitions
    finite = (
        jnp.all(jnp.isfinite(t.s), axis=1)
        & jnp.all(jnp.isfinite(t.a), axis=1)
        & jnp.isfinite(t.r)
        & jnp.isfinite(t.duration)
        & (t.terminal | jnp.all(jnp.isfinite(t.s_next), axis=1))
    )
    keep = t.valid & finite
    zero = lambda x: jnp.where(keep.reshape((-1,) + (1,) * (x.ndim - 1)), x, 0.0)  # noqa: E731
    s_next = jnp.where(jnp.isfinite(t.s_next), t.s_next, 0.0)  # a terminal row's successor is never read
    dropped = jnp.sum((t.valid & ~finite).astype(jnp.int32))
    return dataclasses.replace(t, s=zero(t.s), a=zero(t.a), r=zero(t.r), s_next=zero(s_next), valid=keep), dropped


def n_valid(transitions: Transitions) -> jax.Array:
    """() int32 number of valid rows."""
    return jnp.sum(transitions.valid.astype(jnp.int32))


def append(transitions: Transitions, batch: Transitions) -> Transitions:
    """Write the valid rows of ``batch`` into the buffer (jittable, fixed shapes).

    Empty rows are filled first (lowest index first), then the oldest rows (smallest stamp)
    are overwritten. Written rows get stamps larger than every stamp in the buffer, in batch
    order. If the batch holds more valid rows than the capacity, only its last C are kept.

    Args:
      transitions: the buffer (capacity C).
      batch: B transitions (e.g. from :func:`make_transitions` with a ``valid`` mask).

    Returns:
      The updated buffer.

    Raises:
      ValueError: state or action widths that differ between buffer and batch.
    """
    ds, da = transitions.s.shape[1], transitions.a.shape[1]
    if batch.s.shape[1:] != (ds,) or batch.a.shape[1:] != (da,):
        raise ValueError(
            f"batch has states {batch.s.shape} and actions {batch.a.shape}; expected (B, {ds}) and (B, {da})"
        )
    return _append(transitions, batch)


@jax.jit
def _append(buf: Transitions, batch: Transitions) -> Transitions:
    cap = buf.s.shape[0]
    keep = batch.valid
    rank = jnp.cumsum(keep.astype(jnp.int32)) - 1  # position of each kept row among the added ones
    added = jnp.sum(keep.astype(jnp.int32))
    keep = keep & (rank >= added - cap)  # only the last C survive
    rank = rank - jnp.maximum(added - cap, 0)
    # Slot order: empty rows (index order), then valid rows oldest first.
    key = jnp.where(buf.valid, buf.stamp, -1)
    order = jnp.argsort(key, stable=True)  # (C,)
    slot = jnp.where(keep, order[jnp.clip(rank, 0, cap - 1)], cap)  # cap: out of range → dropped
    top = jnp.max(jnp.where(buf.valid, buf.stamp, -1))
    stamps = (top + 1 + rank).astype(jnp.int32)

    def put(old, new):
        return old.at[slot].set(jnp.asarray(new, old.dtype), mode="drop")

    return Transitions(
        s=put(buf.s, batch.s),
        a=put(buf.a, batch.a),
        r=put(buf.r, batch.r),
        s_next=put(buf.s_next, batch.s_next),
        duration=put(buf.duration, batch.duration),
        terminal=put(buf.terminal, batch.terminal),
        valid=put(buf.valid, jnp.ones_like(batch.valid)),
        stamp=put(buf.stamp, stamps),
    )


# ---------------------------------------------------------------------------------------------
# Targets


def discount_factors(
    transitions: Transitions, gamma: ArrayLike | None = None, beta: ArrayLike | None = None
) -> jax.Array:
    """Per-transition discount φ_i: γ^{d_i} (give ``gamma``) or exp(−β d_i) (give ``beta``).

    For an MDP (d_i = 1) γ^{d_i} = γ; for an SMDP both forms agree for γ = exp(−β)
    (thesis Eq. 7.4 and its footnote).

    Args:
      transitions: the transitions (uses ``duration``, (N,)).
      gamma: () discount per unit of duration, in (0, 1].
      beta: () discount rate ≥ 0.

    Returns:
      (N,) factors φ_i.

    Raises:
      ValueError: neither or both of gamma / beta given, or a concrete value out of range.
    """
    if (gamma is None) == (beta is None):
        raise ValueError(f"give exactly one of gamma={gamma!r} and beta={beta!r}")
    d = transitions.duration
    if gamma is not None:
        check_interval("gamma", gamma, 0.0, 1.0)
        return jnp.power(jnp.asarray(gamma, d.dtype), d)  # γ^{d_i}
    check_nonnegative("beta", beta)
    return jnp.exp(-jnp.asarray(beta, d.dtype) * d)  # thesis Eq. 7.4


def targets(transitions: Transitions, v_next: jax.Array, factors: jax.Array) -> jax.Array:
    """FQI targets Q̃(i) = r_i + φ_i (1 − t_i) V(s'_i) (thesis Eq. 4.1 / 7.4); 0 in invalid rows.

    Args:
      transitions: the N transitions.
      v_next: (N,) V(s'_i).
      factors: (N,) discounts φ_i (:func:`discount_factors`).

    Returns:
      (N,) targets.
    """
    n = transitions.r.shape[0]
    if _shape(v_next) != (n,) or _shape(factors) != (n,):
        raise ValueError(f"v_next {_shape(v_next)} and factors {_shape(factors)} must both have shape ({n},)")
    cont = jnp.where(transitions.terminal, 0.0, factors * v_next)
    return jnp.where(transitions.valid, transitions.r + cont, 0.0)


def _sanitise_values(v, valid):
    """Non-finite greedy values → the worst finite valid value (0 if none); count them."""
    finite = jnp.isfinite(v)
    worst = jnp.min(jnp.where(finite & valid, v, jnp.inf))
    worst = jnp.where(jnp.isfinite(worst), worst, 0.0)
    n_bad = jnp.sum((~finite & valid).astype(jnp.int32))
    return jnp.where(valid, jnp.where(finite, v, worst), 0.0), n_bad


# ---------------------------------------------------------------------------------------------
# Fitted Q-iteration


def fitted_q_iteration(
    fit_q: Callable,
    greedy_value: Callable,
    transitions: Transitions,
    n_iterations: int,
    factors: jax.Array,
    init: ArrayLike | None = None,
    host: bool = False,
) -> FQIResult:
    """Generic FQI (thesis Eqs. 4.1/4.2): L rounds of target computation, regression and max.

    Per iteration k = 0 … L−1: y = :func:`targets` (transitions, V_k(s'), φ);
    Q_{k+1} = ``fit_q(X, y, valid)`` with X = [s, a]; V_{k+1}(s') = ``greedy_value(Q_{k+1}, s')``.

    Args:
      fit_q: ``fit_q(X (N, ds+da), y (N,), valid (N,) bool) -> model``. With ``host=False`` it
        must be traceable and return a pytree of the same structure every iteration.
      greedy_value: ``greedy_value(model, s_next (N, ds)) -> (N,)`` max_a' Q(s', a').
      transitions: the N transitions.
      n_iterations: L ≥ 1.
      factors: (N,) discounts φ_i (:func:`discount_factors`).
      init: optional (N,) V_0(s'_i) (default 0, thesis Algorithm 1).
      host: run a Python loop on NumPy arrays instead of ``lax.scan`` (non-JAX regressors).

    Returns:
      :class:`FQIResult` (model Q_L, V_L(s'), the last targets, per-iteration metrics (L,)).

    Raises:
      ValueError: n_iterations not an integer ≥ 1, factors / init not of shape (N,).
    """
    check_int("n_iterations", n_iterations, 1)
    n = transitions.r.shape[0]
    if _shape(factors) != (n,):
        raise ValueError(f"factors has shape {_shape(factors)}; expected ({n},)")
    if init is not None and _shape(init) != (n,):
        raise ValueError(f"init has shape {_shape(init)}; expected ({n},), V_0 at each s'_i")
    transitions, n_dropped = drop_nonfinite(transitions)
    x = jnp.concatenate([transitions.s, transitions.a], axis=1)
    v0 = jnp.zeros((n,), transitions.r.dtype) if init is None else jnp.asarray(init, transitions.r.dtype)
    if host:
        result = _fqi_host(fit_q, greedy_value, transitions, int(n_iterations), factors, x, v0)
        return dataclasses.replace(result, metrics={**result.metrics, "n_dropped": _repeat(n_dropped, n_iterations)})

    def one(v):
        y = targets(transitions, v, factors)  # thesis Eq. 4.1
        model = fit_q(x, y, transitions.valid)  # thesis Eq. 4.2
        v_new = jnp.asarray(greedy_value(model, transitions.s_next), v.dtype).reshape(n)
        v_new, n_bad = _sanitise_values(v_new, transitions.valid)
        delta = jnp.where(transitions.valid, jnp.abs(v_new - v), 0.0)
        count = jnp.maximum(n_valid(transitions), 1).astype(v.dtype)
        metrics = {"delta_v": jnp.sum(delta) / count, "max_delta_v": jnp.max(delta), "n_nonfinite": n_bad}
        return model, v_new, y, metrics

    model, v, y, m0 = one(v0)  # first iteration outside the scan: it fixes the model's structure

    def step(carry, _):
        model, v, y, metrics = one(carry[1])
        return (model, v, y), metrics

    if n_iterations > 1:
        (model, v, y), ms = lax.scan(step, (model, v, y), None, length=n_iterations - 1)
        metrics = {k: jnp.concatenate([m0[k][None], ms[k]]) for k in m0}
    else:
        metrics = {k: m0[k][None] for k in m0}
    metrics["n_dropped"] = _repeat(n_dropped, n_iterations)
    return FQIResult(model=model, v_next=v, q_targets=y, metrics=metrics)


def _repeat(count: jax.Array, n_iterations: int) -> jax.Array:
    """(L,) the rows :func:`drop_nonfinite` dropped, as a per-iteration metric."""
    return jnp.full((int(n_iterations),), count, jnp.int32)


def _fqi_host(fit_q, greedy_value, transitions, n_iterations, factors, x, v0) -> FQIResult:
    """The Python-loop form of :func:`fitted_q_iteration` for host (NumPy / scikit-learn) regressors."""
    valid = np.asarray(transitions.valid)
    r, term = np.asarray(transitions.r), np.asarray(transitions.terminal)
    phi, x, s_next = np.asarray(factors), np.asarray(x), np.asarray(transitions.s_next)
    v = np.asarray(v0).copy()
    count = max(int(valid.sum()), 1)
    hist: dict[str, list[Any]] = {"delta_v": [], "max_delta_v": [], "n_nonfinite": []}
    model, y = None, None
    for _ in range(n_iterations):
        y = np.where(valid, r + np.where(term, 0.0, phi * v), 0.0).astype(r.dtype)  # thesis Eq. 4.1
        model = fit_q(x, y, valid)  # thesis Eq. 4.2
        v_new = np.asarray(greedy_value(model, s_next), r.dtype).reshape(-1)
        finite = np.isfinite(v_new)
        good = finite & valid
        worst = v_new[good].min() if good.any() else 0.0
        hist["n_nonfinite"].append(int((~finite & valid).sum()))
        v_new = np.where(valid, np.where(finite, v_new, worst), 0.0).astype(r.dtype)
        delta = np.where(valid, np.abs(v_new - v), 0.0)
        hist["delta_v"].append(delta.sum() / count)
        hist["max_delta_v"].append(delta.max())
        v = v_new
    metrics = {
        "delta_v": jnp.asarray(np.asarray(hist["delta_v"], r.dtype)),
        "max_delta_v": jnp.asarray(np.asarray(hist["max_delta_v"], r.dtype)),
        "n_nonfinite": jnp.asarray(np.asarray(hist["n_nonfinite"], np.int32)),
    }
    return FQIResult(model=model, v_next=jnp.asarray(v), q_targets=jnp.asarray(y), metrics=metrics)
