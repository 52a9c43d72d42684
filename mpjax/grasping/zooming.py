"""Zooming (Kleinberg, Slivkins, Upfal 2008): adaptive discretisation of the arm x ∈ [low, high].

A continuum-armed bandit baseline of Kroemer et al. (2010), Sec. 4.1.1: a jittable, pure
``init / ask / tell`` learner for one bandit (``jax.vmap`` runs many; the common interface and
the study driver are in :mod:`mpjax.grasping.bandits`).

Notation:
  t                  pulls of the current phase
  n_v, S_v           pulls and reward sum of the active arm v;  μ_v = S_v / n_v
  L_k = L_0 2^k      length of phase k (doubling trick), k = 0, 1, …
  r_t(v)             confidence radius √(c_r i / (2 + n_v)),  i = log₂ L_k,
                     c_r = 8 in Kleinberg et al. (2008)                                     (Z1)
  I_t(v)             index μ_v + 2 r_t(v)                                                   (Z2)
  D(x, y)            the metric λ |x − y| / (high − low)

Phase k of length L_k = 2^i starts with no active arms; each round the *activation rule*
activates an uncovered point (a point y is covered when D(y, v) ≤ r_t(v) for some active v,
Z1) and the *selection rule* plays the active arm of largest index (Z2). Arms become dense only
where rewards are high.

**Chosen** (the seed says each policy "was tuned to achieve high rewards", with no further
constants):

* c_r (``radius_constant``, default 8 as in KSU 2008), the metric scale λ (``lipschitz``) and
  the first phase length L_0 (``first_phase``) are Params, so a study can tune them. The
  defaults are the reference's constants; the ``cgb-bandit`` reproduction tunes c_r on held-out
  functions and reports the value.
* The activation picks, among the uncovered points (the reference allows "any"), the one
  farthest from every active arm (computed exactly from the sorted balls; the centre when none
  is active; 0 or 1 when the uncovered part touches an end), and
  activates at most one arm per round, in ``init`` and at the end of ``tell`` (i.e. at the start
  of the next round, with the radii after the update). At most ``Config.capacity`` arms are
  active per phase; then activation stops (``info["capped"]``). Ties of the index (e.g. unplayed
  arms, index +∞) are broken uniformly at random with ``ask``'s key.
* ``tell`` recovers the pulled arm from the action (the nearest active arm), so the learner has
  the same ``tell(config, params, state, action, reward)`` as :mod:`mpjax.grasping.cgb`.
* A non-finite reward is recorded as 0, the worst reward of the [0, 1] benchmark, and counted in
  ``state.nonfinite``.

References:
  R. Kleinberg, A. Slivkins, E. Upfal (2008). Multi-armed bandits in metric spaces. STOC, 681–690
    (the zooming algorithm).
  O. Kroemer, R. Detry, J. Piater, J. Peters (2010). Combining active learning and reactive
    control for robot grasping. Robotics and Autonomous Systems 58(9), Sec. 4.1.1.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from jax.typing import ArrayLike, DTypeLike

from mpjax._struct import config_dataclass, pytree_dataclass
from mpjax.grasping import _bandit_common as common
from mpjax.types import Key

__all__ = ["Config", "Params", "State", "ask", "default_params", "init", "radius", "tell"]

NAME = "zooming"


@config_dataclass
class Config:
    """Static sizes of the zooming algorithm.

    Attributes:
      capacity: the most active arms per phase (>= 1).
    """

    capacity: int = 128

    def __post_init__(self) -> None:
        common.check_int("zooming.Config.capacity", self.capacity, 1)


@pytree_dataclass
class Params:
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
class State:
    """Zooming iterate (arrays of length ``capacity``): ``position`` arm locations x_v,
    ``counts`` int32 n_v, ``sums`` S_v, ``active`` bool; ``t``, ``phase``, ``phase_t``,
    ``nonfinite`` () int32 as in :class:`mpjax.grasping.cab1.State`; ``capped`` () bool: an
    activation was refused for lack of capacity in this phase."""

    position: jax.Array
    counts: jax.Array
    sums: jax.Array
    active: jax.Array
    t: jax.Array
    phase: jax.Array
    phase_t: jax.Array
    nonfinite: jax.Array
    capped: jax.Array


def default_params(
    config: Config,
    low: ArrayLike = 0.0,
    high: ArrayLike = 1.0,
    radius_constant: float = 8.0,
    lipschitz: float = 1.0,
    first_phase: int = 2,
    dtype: DTypeLike = jnp.float32,
) -> Params:
    """Zooming constants of KSU 2008: r = √(8 i / (2 + n)), phases of length 2^i from i = 1."""
    del config
    return common.make_params(
        Params, "zooming.Params", low, high, dtype, first_phase, radius_constant=radius_constant, lipschitz=lipschitz
    )


def radius(params: Params, state: State) -> jax.Array:
    """(capacity,) confidence radii r_t(v) = √(c_r i / (2 + n_v)), i = log₂ L_k (Z1)."""
    length = common.phase_length(params.first_phase, state.phase).astype(state.sums.dtype)
    return jnp.sqrt(params.radius_constant * jnp.log2(length) / (2.0 + state.counts))  # Eq. Z1


def _activate(config: Config, params: Params, state: State) -> State:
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
    pos = common.unit(params, state.position)
    half = radius(params, state) / params.lipschitz  # D(y, v) <= r  ⟺  |y − v| <= r / λ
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
    return dataclasses.replace(
        state,
        position=jnp.where(can, state.position.at[slot].set(x), state.position),
        active=jnp.where(can, state.active.at[slot].set(True), state.active),
        capped=state.capped | (want & ~can),
    )


def init(config: Config, params: Params) -> State:
    """Phase 0 with its first arm activated (the centre of the interval)."""
    fields = common.init_phase("zooming.Params", config.capacity, params)
    state = State(
        **fields,
        position=jnp.zeros((config.capacity,), fields["sums"].dtype),
        active=jnp.zeros((config.capacity,), bool),
        capped=jnp.zeros((), bool),
    )
    return _activate(config, params, state)


def ask(key: Key, config: Config, params: Params, state: State) -> tuple[jax.Array, dict]:
    """Selection rule: the active arm of largest index I_t(v) = μ_v + 2 r_t(v) (Z2).

    Returns:
      ``(action (1,), info)``: ``arm`` (slot), ``index``, ``n_arms`` (active), ``phase``, ``capped``.
    """
    mu = state.sums / jnp.maximum(state.counts, 1)
    index = mu + 2.0 * radius(params, state)  # Eq. Z2
    arm = common.random_argmax(key, index, state.active)
    info = {
        "arm": arm.astype(jnp.int32),
        "index": index[arm],
        "n_arms": jnp.sum(state.active).astype(jnp.int32),
        "phase": state.phase,
        "capped": state.capped,
    }
    return state.position[arm][None], info


def tell(config: Config, params: Params, state: State, action: jax.Array, reward: ArrayLike) -> State:
    """Credit the nearest active arm; restart at the end of a phase; then the activation rule."""
    x, r = common.action(action), common.reward(reward)
    r, bad = common.sanitise(r, state.sums.dtype)
    arm = jnp.argmin(jnp.where(state.active, jnp.abs(state.position - x), jnp.inf))
    done, fields = common.credit_phase(params, state, arm, r, bad)
    state = dataclasses.replace(state, **fields, active=state.active & ~done, capped=state.capped & ~done)
    return _activate(config, params, state)
