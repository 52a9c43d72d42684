"""Finite-difference policy gradient (thesis Ch. 9 Sec. 9.3.1.1): least-squares gradient of J perturbations.

Spec §1.3.1: perform J roll-outs with small random perturbations Δw_j of the parameters,
expand J(w + Δw_j) ≈ J(w) + Δw_jᵀ ∇J to first order and solve for the gradient by least squares

  ∇_FD J(w) = (ΔWᵀ ΔW)⁻¹ ΔWᵀ ΔJ,   ΔW = [Δw_1ᵀ; …; Δw_Jᵀ] (J, n),
  ΔJ = [J(w + Δw_1) − J(w), …, J(w + Δw_J) − J(w)]ᵀ (J,),

then step along it; on a cost (this project's convention) the step descends:
w ← w − α ∇_FD C(w) (optax ``"sgd"``; ``"adam"`` optional).

Choices (**chosen**, the texts leave them open):

* **The centre is evaluated as an extra sample.** A generation has λ = J + 1 samples: row 0
  is w itself (its cost is the reference J(w) of ΔJ), rows 1 … J are w + Δw_j. The thesis does
  not say how J(w) is estimated (spec §1.3.1); one extra roll-out per generation is the
  unbiased choice for deterministic roll-outs.
* J = 2n perturbations by default (the thesis' footnote: "typically J has to be twice the
  number of parameters"), so λ = 2n + 1.
* Perturbations of size δ (``params.delta``, default 0.1): ``"sign"`` (default) draws every
  coordinate as ±δ with equal probability (Kohl & Stone's fixed-size perturbations without
  their zero option); ``"gaussian"`` draws Δw_j ~ N(0, δ² I).
* The least-squares problem is solved with ``jnp.linalg.lstsq`` (SVD; the minimum-norm
  solution if ΔW is rank deficient). ΔW is recomputed from the told samples (w_j − w_0), so
  samples repaired into bounds are handled consistently.
* Non-finite costs (counted as ``nonfinite``) are **left out** of the regression instead of
  being replaced by the worst cost (a made-up value would bias a regression, not just a
  ranking); when the centre's cost is non-finite, J(w) becomes an unknown of the regression,
  [g; J(w)] = lstsq([ΔW, 1], J(w + Δw_j)) over the finite perturbations.
* Learning rate α = 0.1 by default.

References: N. Kohl, P. Stone (2004), Policy gradient reinforcement learning for fast
quadrupedal locomotion, ICRA; J. Peters, S. Schaal (2006), Policy gradient methods for
robotics, IROS; thesis Ch. 9 Sec. 9.3.1.1.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax.typing import ArrayLike

from mpjax._struct import config_dataclass, pytree_dataclass
from mpjax.search import _common, base
from mpjax.types import Key, Metrics

NAME = "finite_difference"
PERTURBATIONS = ("sign", "gaussian")


@config_dataclass
class Config:
    """Static sizes and switches.

    Attributes:
      n: dimension (≥ 1).
      popsize: λ = J + 1 (the centre plus J perturbations, J ≥ 1); ``None`` → 2n + 1.
      perturbation: ``"sign"`` (±δ per coordinate) or ``"gaussian"`` (N(0, δ² I)).
      optimizer: ``"sgd"`` (w ← w − α g) or ``"adam"``.
    """

    n: int
    # None asks for the default λ, which __post_init__ resolves: the attribute is always an int
    popsize: int = None  # type: ignore[assignment]
    perturbation: str = "sign"
    optimizer: str = "sgd"

    def __post_init__(self) -> None:
        _common.check_int("finite_difference.Config", "n", self.n, 1)
        if self.popsize is None:
            object.__setattr__(self, "popsize", 2 * int(self.n) + 1)
        _common.check_int("finite_difference.Config", "popsize", self.popsize, 2)
        object.__setattr__(self, "n", int(self.n))
        object.__setattr__(self, "popsize", int(self.popsize))
        _common.check_choice("finite_difference.Config", "perturbation", self.perturbation, PERTURBATIONS)
        _common.check_choice("finite_difference.Config", "optimizer", self.optimizer, _common.OPTIMIZERS)

    @property
    def n_perturbations(self) -> int:
        """J = λ − 1."""
        return self.popsize - 1


@pytree_dataclass
class Params:
    """Hyperparameters (scalars; ``delta`` may be (n,)).

    Attributes:
      delta: perturbation size δ > 0.
      learning_rate: α > 0.
    """

    delta: jax.Array
    learning_rate: jax.Array


@pytree_dataclass
class State:
    """mean (n,) w; opt_state: the optax state; generation () int32."""

    mean: jax.Array
    opt_state: object
    generation: jax.Array


def default_params(config: Config, **overrides: ArrayLike) -> Params:
    """δ = 0.1, α = 0.1."""
    del config
    return base.params_with(Params(delta=_common.scalar(0.1), learning_rate=_common.scalar(0.1)), **overrides)


def start(key: Key, mean: jax.Array, config: Config, params: Params) -> State:
    """w = ``mean`` (n,).

    Raises:
      ValueError: ``mean`` not (n,), or a concrete δ or α that is not positive.
    """
    del key
    for name in ("delta", "learning_rate"):
        if jnp.shape(getattr(params, name)) != ():
            raise ValueError(f"params.{name} has shape {jnp.shape(getattr(params, name))}; expected () (a scalar)")
    _common.check_positive("params.delta", params.delta)
    _common.check_positive("params.learning_rate", params.learning_rate)
    return State(
        mean=mean,
        opt_state=_common.optimizer(config.optimizer, 1.0).init(mean),
        generation=jnp.zeros((), jnp.int32),
    )


def ask(key: Key, state: State, config: Config, params: Params) -> tuple[jax.Array, State]:
    """Row 0 the centre w, rows 1 … J the perturbed w + Δw_j. Returns (samples (J + 1, n), state)."""
    dtype = state.mean.dtype
    delta = jnp.asarray(params.delta, dtype)
    shape = (config.n_perturbations, config.n)
    if config.perturbation == "sign":
        dw = delta * jax.random.rademacher(key, shape, dtype)
    else:
        dw = delta * jax.random.normal(key, shape, dtype)
    return jnp.concatenate([state.mean[None, :], state.mean[None, :] + dw]), state


def gradient(samples: jax.Array, fitness: jax.Array) -> jax.Array:
    """∇_FD from samples (J + 1, n) (row 0 the centre) and costs (J + 1,) (module docstring).

    Rows with a non-finite cost are left out of the least squares; if the centre's cost is
    non-finite, J(w) is estimated as the intercept of the regression on the perturbations.
    Returns (n,).
    """
    # a row with a non-finite sample is left out like one with a non-finite cost; masked by a
    # select, not a product (inf · 0 = NaN, and LAPACK's least squares never returns on NaN input)
    row_finite = jnp.all(jnp.isfinite(samples), axis=1)
    finite = jnp.isfinite(fitness) & row_finite
    keep = (finite[1:] & row_finite[0])[:, None]
    dw = jnp.where(keep, samples[1:] - samples[:1], 0.0)
    cost = jnp.where(finite, fitness, 0.0)
    dj = jnp.where(keep[:, 0], cost[1:] - cost[0], 0.0)
    g_centre = jnp.linalg.lstsq(dw, dj)[0]  # (ΔWᵀΔW)⁻¹ΔWᵀΔJ (Sec. 9.3.1.1)
    design = jnp.where(keep, jnp.concatenate([dw, jnp.ones((dw.shape[0], 1), dw.dtype)], axis=1), 0.0)
    g_intercept = jnp.linalg.lstsq(design, jnp.where(keep[:, 0], cost[1:], 0.0))[0][:-1]
    return jnp.where(finite[0], g_centre, g_intercept)


def update(state: State, samples: jax.Array, told: base.Fitness, config: Config, p: Params) -> tuple[State, Metrics]:
    """Least-squares gradient and one descent step (module docstring).

    Args:
      samples: (λ, n), row 0 the centre; told: the costs (λ,) (the gradient uses the raw
        ones; non-finite entries make it non-finite, and it is then zeroed).

    Returns:
      (state, metrics ``grad_norm``, ``center_cost`` (the centre's sanitised cost)).
    """
    grad = _common.finite_or_zero(gradient(samples, told.raw))
    mean, opt_state, _ = _common.descend(config.optimizer, p.learning_rate, grad, state.opt_state, state.mean)
    new = State(mean=mean, opt_state=opt_state, generation=state.generation)  # advanced by base.Method.tell
    return new, dict(grad_norm=jnp.linalg.norm(grad), center_cost=told.clean[0])


def center(state: State) -> jax.Array:
    """The parameters w (n,)."""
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
        evaluation=base.Evaluation.FITNESS,
    )
)
init, tell = METHOD.init, METHOD.tell
