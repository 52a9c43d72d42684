"""Continuum-armed bandit baselines of Kroemer et al. (2010), Sec. 4.1.1: UCBC, CAB1 and Zooming.

Three discretising UCB policies over a 1-D arm x ∈ [low, high], each a jittable, pure
``init / ask / tell`` learner for one bandit (``jax.vmap`` runs many):

    state = init(config, params)
    action, info = ask(key, config, params, state)        # action (1,)
    state = tell(config, params, state, action, reward)   # reward ()

Notation:
  t                  pulls so far (of the current phase for CAB1 and Zooming)
  n_j, S_j           pulls and reward sum of arm j;  μ_j = S_j / n_j
  UCB1 index         μ_j + √(c ln t / n_j), +∞ for n_j = 0;  c = 2 in Auer et al. (2002)   (U1)
  K                  number of arms (intervals or grid points)
  L_k = L_0 2^k      length of phase k (doubling trick), k = 0, 1, …
  r_t(v)             Zooming confidence radius √(c_r i / (2 + n_v)),  i = log₂ L_k,
                     c_r = 8 in Kleinberg et al. (2008)                                     (Z1)
  I_t(v)             Zooming index μ_v + 2 r_t(v)                                           (Z2)
  D(x, y)            the metric λ |x − y| / (high − low)

* **UCBC** (Auer, Ortner, Szepesvári 2007, "UCBC"): [low, high] is cut into K regular intervals,
  which are the arms of UCB1 (U1); the played x is uniform in the chosen interval. The seed fixes
  K = 10 ("tuned to 10"). No phases: the horizon is unknown and K is fixed.
* **CAB1** (Kleinberg 2004): UCB1 (U1) on K uniform grid points; for an unknown horizon the
  doubling trick restarts it at the end of each phase k of length L_k with
  K_k = ⌈a (L_k / ln L_k)^{1/3}⌉ points (Kleinberg's K = ⌈(n / log n)^{1/3}⌉ times a scale a),
  "thus ensuring that the points become denser as the experiment continues" (seed).
* **Zooming** (Kleinberg, Slivkins, Upfal 2008): phase k of length L_k = 2^i starts with no
  active arms; each round the *activation rule* activates an uncovered point (a point y is
  covered when D(y, v) ≤ r_t(v) for some active v, Z1) and the *selection rule* plays the active
  arm of largest index (Z2). Arms become dense only where rewards are high.

**Chosen** (the seed names the references and says each policy "was tuned to achieve high
rewards", with no further constants):

* UCB1's exploration constant c (``exploration``, default 2 as in Auer et al. 2002) and Zooming's
  c_r (``radius_constant``, default 8 as in KSU 2008) are Params, so a study can tune them; the
  phase lengths (``first_phase`` L_0), CAB1's scale a (``arm_scale``) and Zooming's metric scale λ
  (``lipschitz``) likewise. The defaults are the references' constants; the ``cgb-bandit``
  reproduction tunes the discretisation knobs on held-out functions and reports the values.
* CAB1's grid points are the cell centres low + (j + ½)(high − low)/K, j = 0 … K − 1 (Kleinberg
  uses {1/K, …, 1}, which favours the right end); K_k is capped at ``Config.capacity``
  (``info["capped"]`` says when the cap binds).
* Zooming's activation picks, among the uncovered points (the reference allows "any"), the one
  farthest from every active arm (computed exactly from the sorted balls; the centre when none
  is active; 0 or 1 when the uncovered part touches an end), and
  activates at most one arm per round, in ``init`` and at the end of ``tell`` (i.e. at the start
  of the next round, with the radii after the update). At most ``Config.capacity`` arms are
  active per phase; then activation stops (``info["capped"]``). Ties of the index (e.g. unplayed
  arms, index +∞) are broken uniformly at random with ``ask``'s key.
* ``tell`` recovers the pulled arm from the action (UCBC: the interval containing x; CAB1: the
  nearest grid point; Zooming: the nearest active arm), so every learner has the same
  ``tell(config, params, state, action, reward)`` as :mod:`mpjax.grasping.cgb`.
* A non-finite reward is recorded as 0, the worst reward of the [0, 1] benchmark, and counted in
  ``state.nonfinite``.

References:
  P. Auer, N. Cesa-Bianchi, P. Fischer (2002). Finite-time analysis of the multiarmed bandit
    problem. Machine Learning 47, 235–256 (UCB1).
  P. Auer, R. Ortner, C. Szepesvári (2007). Improved rates for the stochastic continuum-armed
    bandit problem. COLT, 454–468 (UCBC).
  R. Kleinberg (2004). Nearly tight bounds for the continuum-armed bandit problem. NIPS 17 (CAB1).
  R. Kleinberg, A. Slivkins, E. Upfal (2008). Multi-armed bandits in metric spaces. STOC, 681–690
    (the zooming algorithm).
  O. Kroemer, R. Detry, J. Piater, J. Peters (2010). Combining active learning and reactive
    control for robot grasping. Robotics and Autonomous Systems 58(9), Sec. 4.1.1.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from mpjax._struct import config_dataclass, pytree_dataclass
from mpjax.types import Key

# ---------------------------------------------------------------------------------------
# validation helpers


def _check_int(owner: str, name: str, value, minimum: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < minimum:
        raise ValueError(f"{owner}.{name}={value!r} must be an integer >= {minimum}")


def _concrete(value):
    try:
        return np.asarray(value)
    except (TypeError, jax.errors.ConcretizationTypeError, jax.errors.TracerArrayConversionError):
        return None  # traced: checked where it was made


def _check_positive(owner: str, name: str, value) -> None:
    v = _concrete(value)
    if v is not None and not np.all(v > 0):
        raise ValueError(f"{owner}.{name}={v.tolist()!r} must be > 0")


def _check_box(owner: str, low, high) -> None:
    lo, hi = _concrete(low), _concrete(high)
    if lo is not None and hi is not None and not np.all(lo < hi):
        raise ValueError(f"{owner}: low={lo.tolist()!r} must be < high={hi.tolist()!r}")


def _check_phase(owner: str, value) -> None:
    v = _concrete(value)
    if v is not None and not np.all(v >= 2):
        raise ValueError(f"{owner}.first_phase={v.tolist()!r} must be >= 2 (a phase of L pulls uses ln L)")


def _check_action(action) -> jax.Array:
    shape = getattr(action, "shape", None)
    if shape != (1,):
        raise ValueError(f"action must have shape (1,); got {shape if shape is not None else type(action).__name__}")
    if not jnp.issubdtype(action.dtype, jnp.floating):
        raise ValueError(f"action must be floating point; got {action.dtype}")
    return action[0]


def _check_reward(reward) -> jax.Array:
    shape = jnp.shape(reward)
    if shape != ():
        raise ValueError(f"reward must be a scalar (); got shape {shape}")
    return jnp.asarray(reward)


def _sanitise(reward, dtype) -> tuple[jax.Array, jax.Array]:
    """(reward with non-finite → 0 (worst), 1 if it was non-finite) — NaN/inf never enter the means."""
    bad = ~jnp.isfinite(reward)
    return jnp.where(bad, 0.0, reward).astype(dtype), bad.astype(jnp.int32)


def _random_argmax(key: Key, values: jax.Array, mask: jax.Array) -> jax.Array:
    """Index of the largest masked value, ties (including +∞ ties) broken uniformly at random."""
    v = jnp.where(mask, values, -jnp.inf)
    best = (v == jnp.max(v)) & mask
    return jnp.argmax(jnp.where(best, jax.random.gumbel(key, v.shape, jnp.float32), -jnp.inf))


def _ucb1(sums: jax.Array, counts: jax.Array, t: jax.Array, exploration) -> jax.Array:
    """UCB1 indices (U1): μ_j + √(c ln t / n_j), +∞ where n_j = 0 (Auer et al. 2002, Fig. 1)."""
    n = jnp.maximum(counts, 1).astype(sums.dtype)
    log_t = jnp.log(jnp.maximum(t, 1).astype(sums.dtype))
    return jnp.where(counts > 0, sums / n + jnp.sqrt(exploration * log_t / n), jnp.inf)  # Eq. U1


def _unit(params, x) -> jax.Array:
    """x mapped to [0, 1] of the arm box."""
    return (x - params.low) / (params.high - params.low)


# ---------------------------------------------------------------------------------------
# UCBC


@config_dataclass
class UCBCConfig:
    """Static size of UCBC.

    Attributes:
      n_intervals: K regular intervals of [low, high] (>= 1); the seed's 10.
    """

    n_intervals: int = 10

    def __post_init__(self):
        _check_int("UCBCConfig", "n_intervals", self.n_intervals, 1)


@pytree_dataclass
class UCBCParams:
    """Sweepable constants of UCBC (all ()).

    Attributes:
      exploration: c of the UCB1 index (U1), > 0.
      low, high: the arm interval.
    """

    exploration: jax.Array
    low: jax.Array
    high: jax.Array


@pytree_dataclass
class UCBCState:
    """UCBC iterate: ``counts`` (K,) int32 n_j, ``sums`` (K,) S_j, ``t`` () int32 pulls,
    ``nonfinite`` () int32 non-finite rewards seen."""

    counts: jax.Array
    sums: jax.Array
    t: jax.Array
    nonfinite: jax.Array


def ucbc_default_params(
    config: UCBCConfig, low=0.0, high=1.0, exploration: float = 2.0, dtype=jnp.float32
) -> UCBCParams:
    """UCBC constants: UCB1's c = 2 and the arm interval [low, high]."""
    del config
    _check_positive("UCBCParams", "exploration", exploration)
    _check_box("UCBCParams", low, high)
    c = lambda v: jnp.asarray(v, dtype)  # noqa: E731
    return UCBCParams(exploration=c(exploration), low=c(low), high=c(high))


def ucbc_init(config: UCBCConfig, params: UCBCParams) -> UCBCState:
    """No pulls yet: every interval has index +∞."""
    _check_box("UCBCParams", params.low, params.high)
    k, dtype = config.n_intervals, jnp.asarray(params.low).dtype
    return UCBCState(
        counts=jnp.zeros((k,), jnp.int32),
        sums=jnp.zeros((k,), dtype),
        t=jnp.zeros((), jnp.int32),
        nonfinite=jnp.zeros((), jnp.int32),
    )


def ucbc_ask(key: Key, config: UCBCConfig, params: UCBCParams, state: UCBCState) -> tuple[jax.Array, dict]:
    """Pick the interval of largest UCB1 index (U1), then x uniform in it.

    Returns:
      ``(action (1,), info)`` with ``info["arm"]`` () int32 the interval, ``info["index"]`` () its
      index, ``info["n_arms"]`` () int32 K.
    """
    k_arm, k_x = jax.random.split(key)
    k = config.n_intervals
    index = _ucb1(state.sums, state.counts, state.t, params.exploration)
    arm = _random_argmax(k_arm, index, jnp.ones((k,), bool))
    u = jax.random.uniform(k_x, (), state.sums.dtype)
    width = (params.high - params.low) / k
    x = params.low + (arm.astype(width.dtype) + u) * width  # uniform in the chosen interval (UCBC)
    info = {"arm": arm.astype(jnp.int32), "index": index[arm], "n_arms": jnp.asarray(k, jnp.int32)}
    return jnp.clip(x, params.low, params.high)[None], info


def ucbc_tell(config: UCBCConfig, params: UCBCParams, state: UCBCState, action, reward) -> UCBCState:
    """Credit ``reward`` () to the interval containing ``action`` (1,)."""
    x, r = _check_action(action), _check_reward(reward)
    r, bad = _sanitise(r, state.sums.dtype)
    k = config.n_intervals
    arm = jnp.clip(jnp.floor(_unit(params, x) * k).astype(jnp.int32), 0, k - 1)
    return state.replace(
        counts=state.counts.at[arm].add(1),
        sums=state.sums.at[arm].add(r),
        t=state.t + 1,
        nonfinite=state.nonfinite + bad,
    )


# ---------------------------------------------------------------------------------------
# CAB1


@config_dataclass
class CAB1Config:
    """Static size of CAB1.

    Attributes:
      capacity: the most grid points a phase may have (>= 1); arrays have this length.
    """

    capacity: int = 128

    def __post_init__(self):
        _check_int("CAB1Config", "capacity", self.capacity, 1)


@pytree_dataclass
class CAB1Params:
    """Sweepable constants of CAB1 (all ()).

    Attributes:
      exploration: c of the UCB1 index (U1), > 0.
      arm_scale: a in K_k = ⌈a (L_k / ln L_k)^{1/3}⌉, > 0.
      first_phase: L_0 () int32 >= 2, the length of the first phase (phases double).
      low, high: the arm interval.
    """

    exploration: jax.Array
    arm_scale: jax.Array
    first_phase: jax.Array
    low: jax.Array
    high: jax.Array


@pytree_dataclass
class CAB1State:
    """CAB1 iterate: ``counts`` (capacity,) int32, ``sums`` (capacity,), ``t`` () int32 pulls in
    total, ``phase`` () int32 k, ``phase_t`` () int32 pulls in the phase, ``nonfinite`` () int32."""

    counts: jax.Array
    sums: jax.Array
    t: jax.Array
    phase: jax.Array
    phase_t: jax.Array
    nonfinite: jax.Array


def cab1_default_params(
    config: CAB1Config,
    low=0.0,
    high=1.0,
    exploration: float = 2.0,
    arm_scale: float = 1.0,
    first_phase: int = 16,
    dtype=jnp.float32,
) -> CAB1Params:
    """CAB1 constants: UCB1's c = 2, Kleinberg's K = ⌈(L / ln L)^{1/3}⌉ (a = 1), L_0 = 16."""
    del config
    _check_positive("CAB1Params", "exploration", exploration)
    _check_positive("CAB1Params", "arm_scale", arm_scale)
    _check_phase("CAB1Params", first_phase)
    _check_box("CAB1Params", low, high)
    c = lambda v: jnp.asarray(v, dtype)  # noqa: E731
    return CAB1Params(
        exploration=c(exploration),
        arm_scale=c(arm_scale),
        first_phase=jnp.asarray(first_phase, jnp.int32),
        low=c(low),
        high=c(high),
    )


def _phase_length(first_phase, phase) -> jax.Array:
    return first_phase * jnp.left_shift(jnp.ones((), jnp.int32), phase)


def cab1_n_arms(config: CAB1Config, params: CAB1Params, phase) -> tuple[jax.Array, jax.Array]:
    """``(K_k () int32, capped () bool)``: Kleinberg's ⌈a (L_k / ln L_k)^{1/3}⌉, capped at ``capacity``."""
    length = _phase_length(params.first_phase, phase).astype(params.arm_scale.dtype)
    k = jnp.ceil(params.arm_scale * (length / jnp.log(length)) ** (1.0 / 3.0))
    return jnp.clip(k, 1, config.capacity).astype(jnp.int32), k > config.capacity


def cab1_init(config: CAB1Config, params: CAB1Params) -> CAB1State:
    """Phase 0, no pulls."""
    _check_box("CAB1Params", params.low, params.high)
    _check_phase("CAB1Params", params.first_phase)
    dtype = jnp.asarray(params.low).dtype
    zero = jnp.zeros((), jnp.int32)
    return CAB1State(
        counts=jnp.zeros((config.capacity,), jnp.int32),
        sums=jnp.zeros((config.capacity,), dtype),
        t=zero,
        phase=zero,
        phase_t=zero,
        nonfinite=zero,
    )


def cab1_ask(key: Key, config: CAB1Config, params: CAB1Params, state: CAB1State) -> tuple[jax.Array, dict]:
    """UCB1 (U1) over the phase's K_k grid points.

    Returns:
      ``(action (1,), info)``: ``arm``, ``index``, ``n_arms`` (K_k), ``phase``, ``capped``.
    """
    k, capped = cab1_n_arms(config, params, state.phase)
    mask = jnp.arange(config.capacity) < k
    index = _ucb1(state.sums, state.counts, state.phase_t, params.exploration)
    arm = _random_argmax(key, index, mask)
    x = params.low + (arm + 0.5) / k.astype(state.sums.dtype) * (params.high - params.low)
    info = {"arm": arm.astype(jnp.int32), "index": index[arm], "n_arms": k, "phase": state.phase, "capped": capped}
    return x[None].astype(state.sums.dtype), info


def cab1_tell(config: CAB1Config, params: CAB1Params, state: CAB1State, action, reward) -> CAB1State:
    """Credit the nearest grid point; at the end of a phase restart with a denser grid."""
    x, r = _check_action(action), _check_reward(reward)
    r, bad = _sanitise(r, state.sums.dtype)
    k, _ = cab1_n_arms(config, params, state.phase)
    arm = jnp.clip(jnp.floor(_unit(params, x) * k).astype(jnp.int32), 0, k - 1)
    counts, sums = state.counts.at[arm].add(1), state.sums.at[arm].add(r)
    phase_t = state.phase_t + 1
    done = phase_t >= _phase_length(params.first_phase, state.phase)  # doubling trick: restart
    return state.replace(
        counts=jnp.where(done, 0, counts),
        sums=jnp.where(done, 0.0, sums).astype(sums.dtype),
        t=state.t + 1,
        phase=state.phase + done.astype(jnp.int32),
        phase_t=jnp.where(done, 0, phase_t),
        nonfinite=state.nonfinite + bad,
    )


# ---------------------------------------------------------------------------------------
# Zooming


@config_dataclass
class ZoomingConfig:
    """Static sizes of the zooming algorithm.

    Attributes:
      capacity: the most active arms per phase (>= 1).
    """

    capacity: int = 128

    def __post_init__(self):
        _check_int("ZoomingConfig", "capacity", self.capacity, 1)


@pytree_dataclass
class ZoomingParams:
    """Sweepable constants of Zooming (all ()).

    Attributes:
      radius_constant: c_r of the confidence radius (Z1), > 0 (KSU: 8).
      lipschitz: λ of the metric D(x, y) = λ |x − y| / (high − low), > 0.
      first_phase: L_0 () int32 >= 2 (phases double; the reference's phase i has length 2^i).
      low, high: the arm interval.
    """

    radius_constant: jax.Array
    lipschitz: jax.Array
    first_phase: jax.Array
    low: jax.Array
    high: jax.Array


@pytree_dataclass
class ZoomingState:
    """Zooming iterate (arrays of length ``capacity``): ``position`` arm locations x_v,
    ``counts`` int32 n_v, ``sums`` S_v, ``active`` bool; ``t``, ``phase``, ``phase_t``,
    ``nonfinite`` () int32 as in :class:`CAB1State`; ``capped`` () bool: an activation was
    refused for lack of capacity in this phase."""

    position: jax.Array
    counts: jax.Array
    sums: jax.Array
    active: jax.Array
    t: jax.Array
    phase: jax.Array
    phase_t: jax.Array
    nonfinite: jax.Array
    capped: jax.Array


def zooming_default_params(
    config: ZoomingConfig,
    low=0.0,
    high=1.0,
    radius_constant: float = 8.0,
    lipschitz: float = 1.0,
    first_phase: int = 2,
    dtype=jnp.float32,
) -> ZoomingParams:
    """Zooming constants of KSU 2008: r = √(8 i / (2 + n)), phases of length 2^i from i = 1."""
    del config
    _check_positive("ZoomingParams", "radius_constant", radius_constant)
    _check_positive("ZoomingParams", "lipschitz", lipschitz)
    _check_phase("ZoomingParams", first_phase)
    _check_box("ZoomingParams", low, high)
    c = lambda v: jnp.asarray(v, dtype)  # noqa: E731
    return ZoomingParams(
        radius_constant=c(radius_constant),
        lipschitz=c(lipschitz),
        first_phase=jnp.asarray(first_phase, jnp.int32),
        low=c(low),
        high=c(high),
    )


def zooming_radius(params: ZoomingParams, state: ZoomingState) -> jax.Array:
    """(capacity,) confidence radii r_t(v) = √(c_r i / (2 + n_v)), i = log₂ L_k (Z1)."""
    length = _phase_length(params.first_phase, state.phase).astype(state.sums.dtype)
    return jnp.sqrt(params.radius_constant * jnp.log2(length) / (2.0 + state.counts))  # Eq. Z1


def _activate(config: ZoomingConfig, params: ZoomingParams, state: ZoomingState) -> ZoomingState:
    """Activation rule: activate the uncovered point farthest from every active arm (if any).

    Exact in 1-D: the covered set is the union of the balls [v − r_v/λ, v + r_v/λ]; sorted by
    their left ends, the running maximum of the right ends exposes every uncovered gap. No arm
    lies inside a gap, so the arms nearest to gap j are the running maximum of the positions up
    to ball j and the reverse running minimum from ball j + 1; the best point of a gap is the
    midpoint of those two arms clipped to the gap ([0, ·) → 0 and (·, 1] → 1 at the ends).
    """
    dtype = state.sums.dtype
    inf = jnp.asarray(jnp.inf, dtype)
    act = state.active
    pos = _unit(params, state.position)
    half = zooming_radius(params, state) / params.lipschitz  # D(y, v) <= r  ⟺  |y − v| <= r / λ
    order = jnp.argsort(jnp.where(act, pos - half, inf))
    act_s, pos_s, half_s = act[order], pos[order], half[order]
    lefts = jnp.where(act_s, pos_s - half_s, inf)
    reach = jax.lax.cummax(jnp.where(act_s, pos_s + half_s, -inf))
    arm_left = jax.lax.cummax(jnp.where(act_s, pos_s, -inf))
    arm_right = jax.lax.cummin(jnp.where(act_s, pos_s, inf), reverse=True)
    lo, hi = jnp.maximum(reach[:-1], 0.0), jnp.minimum(lefts[1:], 1.0)  # interior gaps (lo, hi)
    a, b = arm_left[:-1], arm_right[1:]
    x_gap = jnp.clip(0.5 * (a + b), lo, hi)
    any_active = jnp.any(act)
    xs = jnp.concatenate([x_gap, jnp.zeros((1,), dtype), jnp.ones((1,), dtype)])
    ds = jnp.concatenate([jnp.minimum(x_gap - a, b - x_gap), arm_right[:1], 1.0 - arm_left[-1:]])
    ok = jnp.concatenate([act_s[1:] & (lo < hi), (lefts[:1] > 0.0) & any_active, (reach[-1:] < 1.0) & any_active])
    choice = jnp.argmax(jnp.where(ok, ds, -inf))
    x_unit = jnp.where(any_active, xs[choice], 0.5)  # the first arm of a phase: the centre
    want = jnp.any(ok) | ~any_active
    free = ~act
    can = want & jnp.any(free)
    slot = jnp.argmax(free)
    x = params.low + x_unit * (params.high - params.low)
    return state.replace(
        position=jnp.where(can, state.position.at[slot].set(x), state.position),
        active=jnp.where(can, state.active.at[slot].set(True), state.active),
        capped=state.capped | (want & ~can),
    )


def zooming_init(config: ZoomingConfig, params: ZoomingParams) -> ZoomingState:
    """Phase 0 with its first arm activated (the centre of the interval)."""
    _check_box("ZoomingParams", params.low, params.high)
    _check_phase("ZoomingParams", params.first_phase)
    dtype = jnp.asarray(params.low).dtype
    zero = jnp.zeros((), jnp.int32)
    state = ZoomingState(
        position=jnp.zeros((config.capacity,), dtype),
        counts=jnp.zeros((config.capacity,), jnp.int32),
        sums=jnp.zeros((config.capacity,), dtype),
        active=jnp.zeros((config.capacity,), bool),
        t=zero,
        phase=zero,
        phase_t=zero,
        nonfinite=zero,
        capped=jnp.zeros((), bool),
    )
    return _activate(config, params, state)


def zooming_ask(key: Key, config: ZoomingConfig, params: ZoomingParams, state: ZoomingState) -> tuple[jax.Array, dict]:
    """Selection rule: the active arm of largest index I_t(v) = μ_v + 2 r_t(v) (Z2).

    Returns:
      ``(action (1,), info)``: ``arm`` (slot), ``index``, ``n_arms`` (active), ``phase``, ``capped``.
    """
    mu = state.sums / jnp.maximum(state.counts, 1)
    index = mu + 2.0 * zooming_radius(params, state)  # Eq. Z2
    arm = _random_argmax(key, index, state.active)
    info = {
        "arm": arm.astype(jnp.int32),
        "index": index[arm],
        "n_arms": jnp.sum(state.active).astype(jnp.int32),
        "phase": state.phase,
        "capped": state.capped,
    }
    return state.position[arm][None], info


def zooming_tell(config: ZoomingConfig, params: ZoomingParams, state: ZoomingState, action, reward) -> ZoomingState:
    """Credit the nearest active arm; restart at the end of a phase; then the activation rule."""
    x, r = _check_action(action), _check_reward(reward)
    r, bad = _sanitise(r, state.sums.dtype)
    arm = jnp.argmin(jnp.where(state.active, jnp.abs(state.position - x), jnp.inf))
    counts, sums = state.counts.at[arm].add(1), state.sums.at[arm].add(r)
    phase_t = state.phase_t + 1
    done = phase_t >= _phase_length(params.first_phase, state.phase)  # doubling trick: restart
    state = state.replace(
        counts=jnp.where(done, 0, counts),
        sums=jnp.where(done, 0.0, sums).astype(sums.dtype),
        active=state.active & ~done,
        t=state.t + 1,
        phase=state.phase + done.astype(jnp.int32),
        phase_t=jnp.where(done, 0, phase_t),
        nonfinite=state.nonfinite + bad,
        capped=state.capped & ~done,
    )
    return _activate(config, params, state)


# ---------------------------------------------------------------------------------------
# A uniform handle on the three learners, and the study driver


@dataclasses.dataclass(frozen=True)
class Bandit:
    """One learner's functions: ``default_params(config, low, high, **overrides)``,
    ``init(config, params)``, ``ask(key, config, params, state)``, ``tell(config, params, state,
    action, reward)``."""

    name: str
    config_cls: type
    default_params: Callable[..., Any]
    init: Callable[..., Any]
    ask: Callable[..., Any]
    tell: Callable[..., Any]


BANDITS: dict[str, Bandit] = {
    "ucbc": Bandit("UCBC", UCBCConfig, ucbc_default_params, ucbc_init, ucbc_ask, ucbc_tell),
    "cab1": Bandit("CAB1", CAB1Config, cab1_default_params, cab1_init, cab1_ask, cab1_tell),
    "zooming": Bandit("Zooming", ZoomingConfig, zooming_default_params, zooming_init, zooming_ask, zooming_tell),
}


def get(name: str) -> Bandit:
    """The learner ``name`` (``"ucbc"``, ``"cab1"``, ``"zooming"``)."""
    if name not in BANDITS:
        raise ValueError(f"bandit {name!r} is not known; allowed: {', '.join(BANDITS)}")
    return BANDITS[name]


def simulate(
    key: Key,
    ask: Callable,
    tell: Callable,
    state: Any,
    pull: Callable[[Key, jax.Array], tuple[jax.Array, jax.Array]],
    n_trials: int,
) -> tuple[Any, dict]:
    """Run one learner on one bandit for ``n_trials`` pulls in a ``lax.scan``.

    Args:
      key: PRNG key (split into per-trial ask and pull keys).
      ask: ``ask(key, state) -> (action (1,), info)`` (config and params bound).
      tell: ``tell(state, action, reward) -> state``.
      state: the learner's initial state.
      pull: ``pull(key, action (1,)) -> (observed reward (), expected reward ())``.
      n_trials: number of pulls (>= 1).

    Returns:
      ``(final state, trace)`` with ``trace["action"]`` (T, 1), ``trace["reward"]`` (T,) observed,
      ``trace["expected"]`` (T,) expected rewards and ``trace[k]`` (T, ...) for every ``info`` entry.
    """
    _check_int("simulate", "n_trials", n_trials, 1)

    def body(s, k):
        k_ask, k_pull = jax.random.split(k)
        action, info = ask(k_ask, s)
        observed, expected = pull(k_pull, action)
        return tell(s, action, observed), {"action": action, "reward": observed, "expected": expected, **info}

    return jax.lax.scan(body, state, jax.random.split(key, n_trials))


__all__ = [
    "BANDITS",
    "Bandit",
    "CAB1Config",
    "CAB1Params",
    "CAB1State",
    "UCBCConfig",
    "UCBCParams",
    "UCBCState",
    "ZoomingConfig",
    "ZoomingParams",
    "ZoomingState",
    "cab1_ask",
    "cab1_default_params",
    "cab1_init",
    "cab1_n_arms",
    "cab1_tell",
    "get",
    "simulate",
    "ucbc_ask",
    "ucbc_default_params",
    "ucbc_init",
    "ucbc_tell",
    "zooming_ask",
    "zooming_default_params",
    "zooming_init",
    "zooming_radius",
    "zooming_tell",
]
