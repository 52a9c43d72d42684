"""Episodic REINFORCE with a baseline (Williams 1992; thesis Ch. 9 Sec. 9.2.1), step-based.

Learns from a :class:`~mpjax.search.step_based.StepRollouts` record of E rollouts of a
linear-Gaussian policy (usually action noise, Eq. 9.2).

Notation: ψ_i = Σ_t ∇_w log π(a_t^i | s_t^i; w) (P,) the episode's log-likelihood gradient
(the record's ``grad_log`` summed over the executed steps); C_i the episode cost; b (P,) the
baseline; α the learning rate.

  ∇̂ C = (1/E) Σ_i (C_i − b) ψ_i                         (thesis Sec. 9.2.1, on the cost)
  b_h = Σ_i ψ_{i,h}² C_i / Σ_i ψ_{i,h}²                  (optimal baseline, per parameter h)
  w ← w − α ∇̂ C                                          (optax ``"sgd"``; ``"adam"`` optional)

The thesis gives the estimator with a baseline but no formula for it (spec §1.2.1). The
default ``baseline="optimal"`` is the variance-minimising baseline of episodic REINFORCE,
one per parameter component (Peters & Schaal 2008, with the episode's summed
log-likelihood gradient); ``"mean"`` is b = mean_i C_i and ``"none"`` is b = 0.

Choices (**chosen**):

* ``normalize=True`` (default) divides the centred costs C_i − b by the standard deviation of
  the costs of the iteration, so α is independent of the cost's scale (the direction and the
  1/σ-scaling of the vanilla gradient are kept). ``False`` is the plain estimator.
* Defaults E = max(10, 4 + ⌊3 ln n⌋) rollouts, α = 0.05, plain SGD. With normalisation a step
  is about α/σ_eff, σ_eff the exploration's spread in parameter space (ψ ∝ 1/σ): the vanilla
  gradient is not invariant to the parameters' scale, so tune α per problem (the natural
  gradient of eNAC does not need it).
* The record is sanitised by :func:`mpjax.search.step_based.prepare` (non-finite costs worst,
  counted as ``nonfinite``).

References: R. J. Williams (1992), Machine Learning 8; J. Peters, S. Schaal (2008),
Reinforcement learning of motor skills with policy gradients, Neural Networks 21(4);
E. Greensmith, P. Bartlett, J. Baxter (2004), JMLR 5 (baselines).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax.typing import ArrayLike

from mpjax._struct import config_dataclass, pytree_dataclass
from mpjax.search import _common, base, step_based
from mpjax.types import Key, Metrics

NAME = "reinforce"
BASELINES = ("optimal", "mean", "none")


@config_dataclass
class Config:
    """Static sizes and switches.

    Attributes:
      n: number of policy parameters P (≥ 1).
      popsize: E rollouts per iteration (≥ 2); ``None`` → max(10, 4 + ⌊3 ln n⌋).
      baseline: ``"optimal"``, ``"mean"`` or ``"none"``.
      normalize: divide centred costs by their standard deviation.
      optimizer: ``"sgd"`` or ``"adam"``.
    """

    n: int
    # None asks for the default λ, which __post_init__ resolves: the attribute is always an int
    popsize: int = None  # type: ignore[assignment]
    baseline: str = "optimal"
    normalize: bool = True
    optimizer: str = "sgd"

    def __post_init__(self) -> None:
        _common.check_int("reinforce.Config", "n", self.n, 1)
        if self.popsize is None:
            object.__setattr__(self, "popsize", max(10, _common.default_popsize(int(self.n))))
        _common.check_int("reinforce.Config", "popsize", self.popsize, 2)
        object.__setattr__(self, "n", int(self.n))
        object.__setattr__(self, "popsize", int(self.popsize))
        _common.check_choice("reinforce.Config", "baseline", self.baseline, BASELINES)
        _common.check_bool("reinforce.Config", "normalize", self.normalize)
        _common.check_choice("reinforce.Config", "optimizer", self.optimizer, _common.OPTIMIZERS)


@pytree_dataclass
class Params:
    """learning_rate: α > 0."""

    learning_rate: jax.Array


@pytree_dataclass
class State:
    """mean (P,) w; opt_state: optax state; generation () int32."""

    mean: jax.Array
    opt_state: object
    generation: jax.Array


def default_params(config: Config, **overrides: ArrayLike) -> Params:
    """α = 0.05."""
    del config
    return base.params_with(Params(learning_rate=_common.scalar(0.05)), **overrides)


def start(key: Key, mean: jax.Array, config: Config, params: Params) -> State:
    """w = ``mean`` (P,).

    Raises:
      ValueError: ``mean`` not (P,) or a concrete α that is not positive.
    """
    del key
    _common.check_positive("params.learning_rate", params.learning_rate)
    return State(
        mean=mean,
        opt_state=_common.optimizer(config.optimizer, 1.0).init(mean),
        generation=jnp.zeros((), jnp.int32),
    )


def ask(key: Key, state: State, config: Config, params: Params) -> tuple[jax.Array, State]:
    """The mean w once per rollout (the noise is drawn inside the rollouts). Returns ((E, P), state)."""
    del key, params
    return step_based.replicate(state.mean, config.popsize), state


def episode_gradients(prepared: step_based.Prepared) -> jax.Array:
    """ψ_i = Σ_t ∇_w log π over the executed steps. Returns (E, P)."""
    return jnp.sum(prepared.grad_log, axis=1)


def centered_costs(cost: jax.Array, normalize: bool) -> tuple[jax.Array, jax.Array]:
    """(cost (E,) or cost / std, the std used (1 when not normalising))."""
    if not normalize:
        return cost, jnp.ones((), cost.dtype)
    # in units of an exact power of two (1 unless |c| > 2⁵⁰): the squares of costs ~1e36
    # overflowed, the std was inf, and the normalised costs 0 (no step at all)
    s = _common.overflow_scale(cost, limit=2.0**50)
    std = jnp.std(cost / s) * s
    scale = jnp.where(std > 0, std, 1.0)
    return cost / scale, scale


def gradient(psi: jax.Array, cost: jax.Array, baseline: str) -> jax.Array:
    """∇̂ C of the episode gradients ψ (E, P) and costs (E,) with ``baseline``. Returns (P,)."""
    if baseline == "optimal":  # Peters & Schaal 2008: b_h = Σ ψ_h² C / Σ ψ_h²
        psi2 = psi**2
        den = jnp.sum(psi2, axis=0)
        b = jnp.where(den > 0, jnp.sum(psi2 * cost[:, None], axis=0) / jnp.where(den > 0, den, 1.0), 0.0)
    elif baseline == "mean":
        b = jnp.mean(cost) * jnp.ones(psi.shape[1], cost.dtype)
    else:
        b = jnp.zeros(psi.shape[1], cost.dtype)
    return jnp.mean((cost[:, None] - b[None, :]) * psi, axis=0)  # thesis Sec. 9.2.1


def update(
    state: State, samples: jax.Array, prep: step_based.Prepared, config: Config, p: Params
) -> tuple[State, Metrics]:
    """One REINFORCE step from the rollout record (module docstring).

    Args:
      samples: (E, P) the w of each rollout (checked for shape only).
      prep: the E rollouts' record, validated and sanitised (:func:`~mpjax.search.step_based.prepare`).

    Returns:
      (state, metrics ``grad_norm``, ``cost_mean`` (sanitised)).
    """
    cost, _ = centered_costs(prep.cost, config.normalize)
    grad = _common.finite_or_zero(gradient(episode_gradients(prep), cost, config.baseline))
    mean, opt_state, _ = _common.descend(config.optimizer, p.learning_rate, grad, state.opt_state, state.mean)
    new = State(mean=mean, opt_state=opt_state, generation=state.generation)  # advanced by base.Method.tell
    return new, dict(grad_norm=jnp.linalg.norm(grad), cost_mean=jnp.mean(prep.cost))


def center(state: State) -> jax.Array:
    """The policy parameters w (P,)."""
    return state.mean


METHOD = base.register(
    base.Method(
        name=NAME,
        config=Config,
        default_params=default_params,
        start=start,
        ask=ask,
        update=update,
        center=center,
        evaluation=base.Evaluation.ROLLOUTS,
        prepare=step_based.prepare_for,
    )
)
init, tell = METHOD.init, METHOD.tell
