"""CAB1 (Kleinberg 2004): UCB1 on a uniform grid of the arm x ∈ [low, high], made denser by the doubling trick.

A continuum-armed bandit baseline of Kroemer et al. (2010), Sec. 4.1.1: a jittable, pure
``init / ask / tell`` learner for one bandit (``jax.vmap`` runs many; the common interface and
the study driver are in :mod:`mpjax.grasping.bandits`).

Notation:
  t                  pulls of the current phase
  n_j, S_j           pulls and reward sum of grid point j;  μ_j = S_j / n_j
  UCB1 index         μ_j + √(c ln t / n_j), +∞ for n_j = 0;  c = 2 in Auer et al. (2002)   (U1)
  K                  number of arms (grid points)
  L_k = L_0 2^k      length of phase k (doubling trick), k = 0, 1, …

UCB1 (U1) on K uniform grid points; for an unknown horizon the doubling trick restarts it at
the end of each phase k of length L_k with K_k = ⌈a (L_k / ln L_k)^{1/3}⌉ points (Kleinberg's
K = ⌈(n / log n)^{1/3}⌉ times a scale a), "thus ensuring that the points become denser as the
experiment continues" (seed).

**Chosen** (the seed says each policy "was tuned to achieve high rewards", with no further
constants):

* UCB1's exploration constant c (``exploration``, default 2 as in Auer et al. 2002), the scale a
  (``arm_scale``) and the first phase length L_0 (``first_phase``) are Params, so a study can
  tune them. The defaults are the references' constants; the ``cgb-bandit`` reproduction tunes
  c and a on held-out functions and reports the values.
* The grid points are the cell centres low + (j + ½)(high − low)/K, j = 0 … K − 1 (Kleinberg
  uses {1/K, …, 1}, which favours the right end); K_k is capped at ``Config.capacity``
  (``info["capped"]`` says when the cap binds).
* ``tell`` recovers the pulled arm from the action (the nearest grid point), so the learner has
  the same ``tell(config, params, state, action, reward)`` as :mod:`mpjax.grasping.cgb`.
* Ties of the index (e.g. unplayed points, index +∞) are broken uniformly at random with
  ``ask``'s key.
* A non-finite reward is recorded as 0, the worst reward of the [0, 1] benchmark, and counted in
  ``state.nonfinite``.

References:
  P. Auer, N. Cesa-Bianchi, P. Fischer (2002). Finite-time analysis of the multiarmed bandit
    problem. Machine Learning 47, 235–256 (UCB1).
  R. Kleinberg (2004). Nearly tight bounds for the continuum-armed bandit problem. NIPS 17 (CAB1).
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

__all__ = ["Config", "Params", "State", "ask", "default_params", "init", "n_arms", "tell"]

NAME = "cab1"


@config_dataclass
class Config:
    """Static size of CAB1.

    Attributes:
      capacity: the most grid points a phase may have (>= 1); arrays have this length.
    """

    capacity: int = 128

    def __post_init__(self) -> None:
        common.check_int("cab1.Config.capacity", self.capacity, 1)


@pytree_dataclass
class Params:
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
class State:
    """CAB1 iterate: ``counts`` (capacity,) int32, ``sums`` (capacity,), ``t`` () int32 pulls in
    total, ``phase`` () int32 k, ``phase_t`` () int32 pulls in the phase, ``nonfinite`` () int32."""

    counts: jax.Array
    sums: jax.Array
    t: jax.Array
    phase: jax.Array
    phase_t: jax.Array
    nonfinite: jax.Array


def default_params(
    config: Config,
    low: ArrayLike = 0.0,
    high: ArrayLike = 1.0,
    exploration: float = 2.0,
    arm_scale: float = 1.0,
    first_phase: int = 16,
    dtype: DTypeLike = jnp.float32,
) -> Params:
    """CAB1 constants: UCB1's c = 2, Kleinberg's K = ⌈(L / ln L)^{1/3}⌉ (a = 1), L_0 = 16."""
    del config
    return common.make_params(
        Params, "cab1.Params", low, high, dtype, first_phase, exploration=exploration, arm_scale=arm_scale
    )


def n_arms(config: Config, params: Params, phase: jax.Array) -> tuple[jax.Array, jax.Array]:
    """``(K_k () int32, capped () bool)``: Kleinberg's ⌈a (L_k / ln L_k)^{1/3}⌉, capped at ``capacity``."""
    length = common.phase_length(params.first_phase, phase).astype(params.arm_scale.dtype)
    k = jnp.ceil(params.arm_scale * (length / jnp.log(length)) ** (1.0 / 3.0))
    return jnp.clip(k, 1, config.capacity).astype(jnp.int32), k > config.capacity


def init(config: Config, params: Params) -> State:
    """Phase 0, no pulls."""
    return State(**common.init_phase("cab1.Params", config.capacity, params))


def ask(key: Key, config: Config, params: Params, state: State) -> tuple[jax.Array, dict]:
    """UCB1 (U1) over the phase's K_k grid points.

    Returns:
      ``(action (1,), info)``: ``arm``, ``index``, ``n_arms`` (K_k), ``phase``, ``capped``.
    """
    k, capped = n_arms(config, params, state.phase)
    mask = jnp.arange(config.capacity) < k
    index = common.ucb1(state.sums, state.counts, state.phase_t, params.exploration)
    arm = common.random_argmax(key, index, mask)
    x = params.low + (arm + 0.5) / k.astype(state.sums.dtype) * (params.high - params.low)
    info = {"arm": arm.astype(jnp.int32), "index": index[arm], "n_arms": k, "phase": state.phase, "capped": capped}
    return x[None].astype(state.sums.dtype), info


def tell(config: Config, params: Params, state: State, action: jax.Array, reward: ArrayLike) -> State:
    """Credit the nearest grid point; at the end of a phase restart with a denser grid."""
    x, r = common.action(action), common.reward(reward)
    r, bad = common.sanitise(r, state.sums.dtype)
    k, _ = n_arms(config, params, state.phase)
    arm = jnp.clip(jnp.floor(common.unit(params, x) * k).astype(jnp.int32), 0, k - 1)
    _, fields = common.credit_phase(params, state, arm, r, bad)
    return dataclasses.replace(state, **fields)
