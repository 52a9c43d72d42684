"""Reward-weighted regression (RWR), episode-based: the M-projection of thesis Sec. 10.3.1.

Thesis Ch. 10 §10.3.1 (spec §2.3): with a binary reward event, p(R | τ) ∝ exp(−C(τ)), the
sample-based EM lower bound of a search distribution p(w; θ) is

  L(q, θ_new) = Σ_i p(R | w_i) log p(w_i; θ_new) + const = −KL(p_R ‖ p(·; θ_new)) + const,

so the M-step is the M-projection of the reward-weighted sample distribution, which for a
Gaussian family is the **weighted maximum-likelihood fit** with weights p(R | w_i). PoWER and
RWR (Kober & Peters 2010) are of this kind. This module is the episode-based variant: a
Gaussian N(m, Σ) over the whole parameter vector, one sample per episode (the kernelised,
contextual form of Kober et al. 2010 is CRKR, a separate module).

Notation: λ samples w_i ~ N(m, Σ) with costs C_i; β > 0 the inverse temperature.

  Ĉ_i = (C_i − min_j C_j) / (max_j C_j − min_j C_j)      (normalised cost, in [0, 1])
  d_i = exp(−β Ĉ_i)                                      (the transform p(R | w_i) ∝ exp(−β Ĉ_i))
  m ← Σ_i d_i w_i / Σ_i d_i                              (weighted ML mean)
  Σ ← Σ_i d_i (w_i − m)(w_i − m)ᵀ / Σ_i d_i + ε I        (weighted ML covariance)

Choices (**chosen**):

* The exponential transform of the **range-normalised** cost (as PI²'s, h = β): invariant to
  shifts and scales of the cost, so β is a pure selection pressure; β = 10 by default
  (the best sample weighs e¹⁰ times the worst). The thesis' p(R|τ) ∝ exp(−C) is β·range = 1
  without normalisation.
* ``covariance``: ``"full"`` (default), ``"diag"`` (the diagonal of the weighted fit) or
  ``"fixed"`` (Σ stays σ₀² I: only the mean is regressed).
* The weighted ML covariance (normalised by Σ d_i, not the unbiased correction) around the
  **new** mean, blended with the old one, Σ ← β_Σ Σ̂ + (1 − β_Σ) Σ (β_Σ = ``smoothing``,
  default 0.5): the pure M-step shrinks Σ by roughly the effective sample fraction every
  generation and stalls early; β_Σ = 1 is the pure M-projection. ε = ``min_variance``
  (default 0) plus a tiny jitter keeps the Cholesky factor finite.
* Defaults λ = 4·(4 + ⌊3 ln n⌋), σ₀ = 1. Non-finite costs rank worst (``nonfinite``).

References: J. Peters, S. Schaal (2007), Reinforcement learning by reward-weighted regression
for operational space control, ICML; J. Kober, J. Peters (2010), Policy search for motor
primitives in robotics, Machine Learning 84; G. Neumann (2011), Variational inference for
policy search in changing situations, ICML (thesis Ch. 10).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax.typing import ArrayLike

from mpjax._struct import config_dataclass, pytree_dataclass
from mpjax.search import _common, base
from mpjax.types import Key, Metrics

NAME = "rwr"
COVARIANCES = ("full", "diag", "fixed")


@config_dataclass
class Config:
    """Static sizes and switches of RWR.

    Attributes:
      n: dimension (≥ 1).
      popsize: λ (≥ 2); ``None`` → 4·(4 + ⌊3 ln n⌋), resolved at construction.
      covariance: ``"full"``, ``"diag"`` or ``"fixed"`` (module docstring).
    """

    n: int
    # None asks for the default λ, which __post_init__ resolves: the attribute is always an int
    popsize: int = None  # type: ignore[assignment]
    covariance: str = "full"

    def __post_init__(self) -> None:
        _common.check_int("rwr.Config", "n", self.n, 1)
        if self.popsize is None:
            object.__setattr__(self, "popsize", 4 * _common.default_popsize(int(self.n)))
        _common.check_int("rwr.Config", "popsize", self.popsize, 2)
        object.__setattr__(self, "n", int(self.n))
        object.__setattr__(self, "popsize", int(self.popsize))
        _common.check_choice("rwr.Config", "covariance", self.covariance, COVARIANCES)


@pytree_dataclass
class Params:
    """Hyperparameters (scalars ()).

    Attributes:
      sigma0: initial standard deviation σ₀ > 0 (Σ₀ = σ₀² I).
      beta: inverse temperature β > 0 of the reward transform.
      smoothing: β_Σ ∈ (0, 1], weight of the new covariance.
      min_variance: ε ≥ 0 added to the diagonal of Σ.
    """

    sigma0: jax.Array
    beta: jax.Array
    smoothing: jax.Array
    min_variance: jax.Array


State = _common.GaussianState  # RWR iterate: mean (n,), cov (n, n), chol (n, n), generation ()


def default_params(config: Config, **overrides: ArrayLike) -> Params:
    """σ₀ = 1, β = 10, β_Σ = 0.5, ε = 0 (module docstring); ``overrides`` replace fields."""
    del config
    f = _common.scalar
    return base.params_with(Params(sigma0=f(1.0), beta=f(10.0), smoothing=f(0.5), min_variance=f(0.0)), **overrides)


def start(key: Key, mean: jax.Array, config: Config, params: Params) -> State:
    """m = ``mean`` (n,), Σ = σ₀² I.

    Raises:
      ValueError: a concrete hyperparameter out of range.
    """
    del key
    base.check_sigma(params.sigma0, "params.sigma0")
    _common.check_positive("params.beta", params.beta)
    _common.check_interval("params.smoothing", params.smoothing, 0.0, 1.0)
    _common.check_nonnegative("params.min_variance", params.min_variance)
    return _common.isotropic_gaussian(mean, params.sigma0)


def ask(key: Key, state: State, config: Config, params: Params) -> tuple[jax.Array, State]:
    """λ samples m + L z, z ~ N(0, I). Returns (samples (λ, n), state unchanged)."""
    del params
    return _common.sample_gaussian(key, state, config.popsize), state


def weights(fitness: jax.Array, beta: jax.Array) -> jax.Array:
    """d_i = exp(−β Ĉ_i) of costs (λ,) (finite), normalised to sum 1. Returns (λ,)."""
    shifted, span = _common.minmax_scale(fitness, axis=0)
    span = jnp.where(span > 0, span, 1.0)
    d = jnp.exp(-beta * shifted / span)
    return d / jnp.sum(d)


def update(state: State, samples: jax.Array, told: base.Fitness, config: Config, p: Params) -> tuple[State, Metrics]:
    """The weighted ML fit (module docstring).

    Args:
      samples: (λ, n); told: the costs (λ,) (``clean``: non-finite → worst).

    Returns:
      (state, metrics ``sigma`` (√ mean diag Σ), ``effective_samples`` (1/Σ d̃_i² of the
      normalised weights)).
    """
    dtype = state.mean.dtype
    d = weights(told.clean, p.beta)
    x = samples
    mean = d @ x  # weighted ML mean (M-projection, thesis Sec. 10.3.1)
    eye = jnp.eye(config.n, dtype=dtype)
    if config.covariance == "fixed":
        cov = state.cov
    else:
        centered = x - mean[None, :]
        cov_hat = (centered * d[:, None]).T @ centered  # weighted ML covariance
        if config.covariance == "diag":
            cov_hat = jnp.diag(jnp.diag(cov_hat))
        cov = p.smoothing * cov_hat + (1 - p.smoothing) * state.cov + p.min_variance * eye
        cov = 0.5 * (cov + cov.T)
    new = _common.refit_gaussian(state, mean, cov)
    metrics = dict(
        sigma=jnp.sqrt(jnp.mean(jnp.diag(cov))),
        effective_samples=1.0 / jnp.sum(d**2),
    )
    return new, metrics


def center(state: State) -> jax.Array:
    """The mean m (n,)."""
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
        spread=_common.gaussian_spread,
        condition=_common.gaussian_condition,
    )
)
init, tell = METHOD.init, METHOD.tell
