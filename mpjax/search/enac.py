"""Episodic natural actor-critic (eNAC; Peters & Schaal 2008), step-based.

Thesis Ch. 9 Sec. 9.2.1 (spec §1.2.1): the natural gradient ∇_NAC J = F(w)⁻¹ ∇_RF J, with the
Fisher information F(w) = E_τ[∇ log p(τ; w) ∇ log p(τ; w)ᵀ] (the thesis prints ∇p: a typo),
is invariant to reparametrisations and converges "an order of magnitude faster" than
REINFORCE. The thesis gives no estimator; eNAC's (Peters & Schaal 2008) regresses the
episode returns on the compatible features of the episode plus a constant:

  ψ_i = Σ_t ∇_w log π(a_t^i | s_t^i; w)   (P,)    (the record's ``grad_log`` summed over steps)
  [g; v] = argmin Σ_i (C_i − ψ_iᵀ g − v)²  = (ΨᵀΨ + ρI)⁻¹ Ψᵀ C,   Ψ = [ψ_i ᵀ, 1] (E, P + 1)
  w ← w − α g                                   (g = the natural gradient of the cost)

v estimates J(w) (the value of the start state, the "baseline" of the regression; reported
relative to the mean cost, which is subtracted before the regression for conditioning).

Choices (**chosen**):

* ``normalize=True`` (default) regresses C_i / std(C) instead of C_i, so the step size α is
  independent of the cost's scale. For a Gaussian policy the natural gradient scales with the
  exploration variance (g ≈ Σ ∇C), so with normalisation a step is about α exploration
  standard deviations; α = 0.5 by default, plain SGD.
* ρ = ``params.ridge`` (default 10⁻⁶) times the mean diagonal of ΨᵀΨ regularises the normal
  equations (needed when E ≤ P + 1 or ψ is nearly collinear); E = 2(n + 1) rollouts by default,
  twice the number of regression unknowns.
* The record is sanitised by :func:`mpjax.search.step_based.prepare` (``nonfinite``).

References: J. Peters, S. Schaal (2008), Natural actor-critic, Neurocomputing 71(7–9);
J. Peters, S. Schaal (2008), Reinforcement learning of motor skills with policy gradients,
Neural Networks 21(4); S. Amari (1998), Natural gradient works efficiently in learning.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax.typing import ArrayLike

from mpjax._struct import config_dataclass, pytree_dataclass
from mpjax.search import _common, base, step_based
from mpjax.search.reinforce import centered_costs, episode_gradients
from mpjax.types import Key, Metrics

NAME = "enac"


@config_dataclass
class Config:
    """Static sizes and switches.

    Attributes:
      n: number of policy parameters P (≥ 1).
      popsize: E rollouts per iteration (≥ 2); ``None`` → 2(n + 1).
      normalize: regress C / std(C).
      optimizer: ``"sgd"`` or ``"adam"``.
    """

    n: int
    # None asks for the default λ, which __post_init__ resolves: the attribute is always an int
    popsize: int = None  # type: ignore[assignment]
    normalize: bool = True
    optimizer: str = "sgd"

    def __post_init__(self) -> None:
        _common.check_int("enac.Config", "n", self.n, 1)
        if self.popsize is None:
            object.__setattr__(self, "popsize", 2 * (int(self.n) + 1))
        _common.check_int("enac.Config", "popsize", self.popsize, 2)
        object.__setattr__(self, "n", int(self.n))
        object.__setattr__(self, "popsize", int(self.popsize))
        _common.check_bool("enac.Config", "normalize", self.normalize)
        _common.check_choice("enac.Config", "optimizer", self.optimizer, _common.OPTIMIZERS)


@pytree_dataclass
class Params:
    """learning_rate: α > 0; ridge: ρ ≥ 0 (relative to the mean diagonal of ΨᵀΨ)."""

    learning_rate: jax.Array
    ridge: jax.Array


@pytree_dataclass
class State:
    """mean (P,) w; opt_state: optax state; generation () int32."""

    mean: jax.Array
    opt_state: object
    generation: jax.Array


def default_params(config: Config, **overrides: ArrayLike) -> Params:
    """α = 0.5, ρ = 10⁻⁶."""
    del config
    return base.params_with(Params(learning_rate=_common.scalar(0.5), ridge=_common.scalar(1e-6)), **overrides)


def start(key: Key, mean: jax.Array, config: Config, params: Params) -> State:
    """w = ``mean`` (P,).

    Raises:
      ValueError: ``mean`` not (P,), a concrete α that is not positive or a negative ρ.
    """
    del key
    _common.check_positive("params.learning_rate", params.learning_rate)
    _common.check_nonnegative("params.ridge", params.ridge)
    return State(
        mean=mean,
        opt_state=_common.optimizer(config.optimizer, 1.0).init(mean),
        generation=jnp.zeros((), jnp.int32),
    )


def ask(key: Key, state: State, config: Config, params: Params) -> tuple[jax.Array, State]:
    """The mean w once per rollout. Returns ((E, P), state)."""
    del key, params
    return step_based.replicate(state.mean, config.popsize), state


def natural_gradient(psi: jax.Array, cost: jax.Array, ridge: jax.Array) -> tuple[jax.Array, jax.Array]:
    """The eNAC regression of costs (E,) on [ψ (E, P), 1]. Returns (g (P,), v ())."""
    design = jnp.concatenate([psi, jnp.ones((psi.shape[0], 1), psi.dtype)], axis=1)
    gram = design.T @ design
    scale = jnp.mean(jnp.diag(gram))
    eye = jnp.eye(gram.shape[0], dtype=gram.dtype)
    coef = jnp.linalg.solve(gram + (ridge * scale + jnp.finfo(gram.dtype).tiny) * eye, design.T @ cost)
    return coef[:-1], coef[-1]


def update(
    state: State, samples: jax.Array, prep: step_based.Prepared, config: Config, p: Params
) -> tuple[State, Metrics]:
    """One eNAC step from the rollout record (module docstring).

    Args:
      samples: (E, P) the w of each rollout (checked for shape only).
      prep: the E rollouts' record, validated and sanitised (:func:`~mpjax.search.step_based.prepare`).

    Returns:
      (state, metrics ``grad_norm`` (‖g‖), ``value`` (v, in units of the regressed costs),
      ``cost_mean`` (sanitised)).
    """
    cost, _ = centered_costs(prep.cost - jnp.mean(prep.cost), config.normalize)
    g, v = natural_gradient(episode_gradients(prep), cost, p.ridge)
    g = _common.finite_or_zero(g)
    mean, opt_state, _ = _common.descend(config.optimizer, p.learning_rate, g, state.opt_state, state.mean)
    new = State(mean=mean, opt_state=opt_state, generation=state.generation)  # advanced by base.Method.tell
    metrics = dict(grad_norm=jnp.linalg.norm(g), value=v, cost_mean=jnp.mean(prep.cost))
    return new, metrics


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
