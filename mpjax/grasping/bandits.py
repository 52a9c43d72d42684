"""Continuum-armed bandit baselines of Kroemer et al. (2010), Sec. 4.1.1: one handle on UCBC, CAB1 and Zooming.

Three discretising UCB policies over a 1-D arm x ∈ [low, high], each a jittable, pure
``init / ask / tell`` learner for one bandit (``jax.vmap`` runs many), in its own module:

    state = init(config, params)
    action, info = ask(key, config, params, state)        # action (1,)
    state = tell(config, params, state, action, reward)   # reward ()

* :mod:`mpjax.grasping.ucbc` — UCBC (Auer, Ortner, Szepesvári 2007): UCB1 on K regular
  intervals, x uniform in the chosen one.
* :mod:`mpjax.grasping.cab1` — CAB1 (Kleinberg 2004): UCB1 on K uniform grid points, made denser
  by the doubling trick.
* :mod:`mpjax.grasping.zooming` — Zooming (Kleinberg, Slivkins, Upfal 2008): arms activated
  where the confidence balls leave points uncovered, dense only where rewards are high.

This module holds what the study needs of all three: :class:`Bandit` (a learner's functions),
the registry :data:`BANDITS` / :func:`get`, and :func:`simulate`, one learner on one bandit in a
``lax.scan``. Every learner's ``tell`` recovers the pulled arm from the action, so all have the
same ``tell(config, params, state, action, reward)`` as :mod:`mpjax.grasping.cgb`.

References:
  O. Kroemer, R. Detry, J. Piater, J. Peters (2010). Combining active learning and reactive
    control for robot grasping. Robotics and Autonomous Systems 58(9), Sec. 4.1.1.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import jax

from mpjax._checks import check_int
from mpjax.grasping import cab1, ucbc, zooming
from mpjax.types import Key

__all__ = ["BANDITS", "Bandit", "get", "simulate"]


@dataclasses.dataclass(frozen=True)
class Bandit:
    """One learner's functions: ``default_params(config, low, high, **overrides)``,
    ``init(config, params)``, ``ask(key, config, params, state)``, ``tell(config, params, state,
    action, reward)``; ``name`` is its label in reports."""

    name: str
    config_cls: type
    default_params: Callable[..., Any]
    init: Callable[..., Any]
    ask: Callable[..., Any]
    tell: Callable[..., Any]


def _bandit(name: str, module) -> Bandit:
    return Bandit(name, module.Config, module.default_params, module.init, module.ask, module.tell)


BANDITS: dict[str, Bandit] = {
    ucbc.NAME: _bandit("UCBC", ucbc),
    cab1.NAME: _bandit("CAB1", cab1),
    zooming.NAME: _bandit("Zooming", zooming),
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
      n_trials: number of pulls (≥ 1).

    Returns:
      ``(final state, trace)`` with ``trace["action"]`` (T, 1), ``trace["reward"]`` (T,) observed,
      ``trace["expected"]`` (T,) expected rewards and ``trace[k]`` (T, ...) for every ``info`` entry.
    """
    check_int("simulate.n_trials", n_trials, 1)

    def body(s, k):
        k_ask, k_pull = jax.random.split(k)
        action, info = ask(k_ask, s)
        observed, expected = pull(k_pull, action)
        return tell(s, action, observed), {"action": action, "reward": observed, "expected": expected, **info}

    return jax.lax.scan(body, state, jax.random.split(key, n_trials))
