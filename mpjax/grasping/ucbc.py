"""UCBC (Auer, Ortner, Szepesvári 2007): UCB1 on K regular intervals of the arm x ∈ [low, high].

A continuum-armed bandit baseline of Kroemer et al. (2010), Sec. 4.1.1: a jittable, pure
``init / ask / tell`` learner for one bandit (``jax.vmap`` runs many; the common interface and
the study driver are in :mod:`mpjax.grasping.bandits`).

Notation:
  t                  pulls so far
  n_j, S_j           pulls and reward sum of interval j;  μ_j = S_j / n_j
  UCB1 index         μ_j + √(c ln t / n_j), +∞ for n_j = 0;  c = 2 in Auer et al. (2002)   (U1)
  K                  number of arms (intervals)

[low, high] is cut into K regular intervals, which are the arms of UCB1 (U1); the played x is
uniform in the chosen interval. The seed fixes K = 10 ("tuned to 10"). No phases: the horizon
is unknown and K is fixed.

**Chosen** (the seed says each policy "was tuned to achieve high rewards", with no further
constants):

* UCB1's exploration constant c (``exploration``, default 2 as in Auer et al. 2002) is a Params
  field, so a study can tune it; the ``cgb-bandit`` reproduction does and reports the value.
* ``tell`` recovers the pulled arm from the action (the interval containing x), so the learner
  has the same ``tell(config, params, state, action, reward)`` as :mod:`mpjax.grasping.cgb`.
* Ties of the index (e.g. unplayed intervals, index +∞) are broken uniformly at random with
  ``ask``'s key.
* A non-finite reward is recorded as 0, the worst reward of the [0, 1] benchmark, and counted in
  ``state.nonfinite``.

References:
  P. Auer, N. Cesa-Bianchi, P. Fischer (2002). Finite-time analysis of the multiarmed bandit
    problem. Machine Learning 47, 235–256 (UCB1).
  P. Auer, R. Ortner, C. Szepesvári (2007). Improved rates for the stochastic continuum-armed
    bandit problem. COLT, 454–468 (UCBC).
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

__all__ = ["Config", "Params", "State", "ask", "default_params", "init", "tell"]

NAME = "ucbc"


@config_dataclass
class Config:
    """Static size of UCBC.

    Attributes:
      n_intervals: K regular intervals of [low, high] (>= 1); the seed's 10.
    """

    n_intervals: int = 10

    def __post_init__(self) -> None:
        common.check_int("ucbc.Config.n_intervals", self.n_intervals, 1)


@pytree_dataclass
class Params:
    """Sweepable constants of UCBC (all ()).

    Attributes:
      exploration: c of the UCB1 index (U1), > 0.
      low, high: the arm interval.
    """

    exploration: jax.Array
    low: jax.Array
    high: jax.Array


@pytree_dataclass
class State:
    """UCBC iterate: ``counts`` (K,) int32 n_j, ``sums`` (K,) S_j, ``t`` () int32 pulls,
    ``nonfinite`` () int32 non-finite rewards seen."""

    counts: jax.Array
    sums: jax.Array
    t: jax.Array
    nonfinite: jax.Array


def default_params(
    config: Config,
    low: ArrayLike = 0.0,
    high: ArrayLike = 1.0,
    exploration: float = 2.0,
    dtype: DTypeLike = jnp.float32,
) -> Params:
    """UCBC constants: UCB1's c = 2 and the arm interval [low, high]."""
    del config
    return common.make_params(Params, "ucbc.Params", low, high, dtype, exploration=exploration)


def init(config: Config, params: Params) -> State:
    """No pulls yet: every interval has index +∞."""
    common.check_box("ucbc.Params", params.low, params.high)
    k, dtype = config.n_intervals, jnp.asarray(params.low).dtype
    return State(
        counts=jnp.zeros((k,), jnp.int32),
        sums=jnp.zeros((k,), dtype),
        t=jnp.zeros((), jnp.int32),
        nonfinite=jnp.zeros((), jnp.int32),
    )


def ask(key: Key, config: Config, params: Params, state: State) -> tuple[jax.Array, dict]:
    """Pick the interval of largest UCB1 index (U1), then x uniform in it.

    Returns:
      ``(action (1,), info)`` with ``info["arm"]`` () int32 the interval, ``info["index"]`` () its
      index, ``info["n_arms"]`` () int32 K.
    """
    k_arm, k_x = jax.random.split(key)
    k = config.n_intervals
    index = common.ucb1(state.sums, state.counts, state.t, params.exploration)
    arm = common.random_argmax(k_arm, index, jnp.ones((k,), bool))
    u = jax.random.uniform(k_x, (), state.sums.dtype)
    width = (params.high - params.low) / k
    x = params.low + (arm.astype(width.dtype) + u) * width  # uniform in the chosen interval (UCBC)
    info = {"arm": arm.astype(jnp.int32), "index": index[arm], "n_arms": jnp.asarray(k, jnp.int32)}
    return jnp.clip(x, params.low, params.high)[None], info


def tell(config: Config, params: Params, state: State, action: jax.Array, reward: ArrayLike) -> State:
    """Credit ``reward`` () to the interval containing ``action`` (1,)."""
    x, r = common.action(action), common.reward(reward)
    r, bad = common.sanitise(r, state.sums.dtype)
    k = config.n_intervals
    arm = jnp.clip(jnp.floor(common.unit(params, x) * k).astype(jnp.int32), 0, k - 1)
    return dataclasses.replace(
        state,
        counts=state.counts.at[arm].add(1),
        sums=state.sums.at[arm].add(r),
        t=state.t + 1,
        nonfinite=state.nonfinite + bad,
    )
