"""Cross-entropy method (CEM): refit a Gaussian to the elite fraction of each generation.

Thesis Ch. 9 Sec. 9.3.2 names Cross-Entropy search (Mannor et al. 2003; de Boer et al. 2005)
next to CMA-ES as a stochastic optimiser that samples offspring w_j ~ N(m_k, Σ_k), weights
them by their return and refits the Gaussian; it gives no update equations. The standard
form is implemented (spec §1.3.3 [X]).

Notation: n dimension; λ population; N_e = max(2, round(ρ λ)) elites, ρ the elite fraction;
m mean, Σ covariance, L its Cholesky factor; w_{i:λ} the i-th best sample (smallest cost).

One generation:

  w_j = m + L z_j,  z_j ~ N(0, I)                                 (sampling, Σ = L Lᵀ)
  m̂ = (1/N_e) Σ_{i≤N_e} w_{i:λ}                                    (elite mean)
  Σ̂ = (1/N_e) Σ_{i≤N_e} (w_{i:λ} − m̂)(w_{i:λ} − m̂)ᵀ                (elite ML covariance;
                                                                    its diagonal if ``diagonal``)
  m ← β_m m̂ + (1 − β_m) m,  Σ ← β_Σ Σ̂ + (1 − β_Σ) Σ + z_k I        (smoothing, extra noise)
  z_k = z₀ γᵏ                                                       (decaying extra noise)

Choices (**chosen**; the thesis gives none):

* Elite statistics are the maximum-likelihood ones (divide by N_e) around the new elite mean.
* Smoothing (de Boer et al. 2005, "smoothed updating") of mean and covariance, defaults
  β_m = 1 (no smoothing of the mean) and β_Σ = 0.3: a pure elite refit collapses the
  covariance in a few generations when N_e is small compared with n.
* Extra noise z_k I (Szita & Lőrincz 2006, "noisy cross-entropy") with a geometric decay;
  default z₀ = 0 (off), γ = 0.9.
* Defaults λ = 4·(4 + ⌊3 ln n⌋) (four times CMA-ES's λ: the elite covariance needs several
  samples per dimension), ρ = 0.25, σ₀ = 1 (Σ₀ = σ₀² I).
* A tiny jitter keeps L finite; non-finite costs rank worst (counted as ``nonfinite``).

References: R. Y. Rubinstein, D. P. Kroese (2004), The Cross-Entropy Method; P.-T. de Boer,
D. P. Kroese, S. Mannor, R. Y. Rubinstein (2005), A tutorial on the cross-entropy method,
Ann. Oper. Res. 134; S. Mannor, R. Rubinstein, Y. Gat (2003), The cross-entropy method for
fast policy search, ICML; I. Szita, A. Lőrincz (2006), Learning Tetris using the noisy
cross-entropy method, Neural Computation 18.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax.typing import ArrayLike

from mpjax._struct import config_dataclass, pytree_dataclass
from mpjax.search import _common, base
from mpjax.types import Key, Metrics

NAME = "cem"


@config_dataclass
class Config:
    """Static sizes and switches of CEM.

    Attributes:
      n: dimension (≥ 1).
      popsize: λ (≥ 2); ``None`` → 4·(4 + ⌊3 ln n⌋), resolved at construction.
      elite_fraction: ρ ∈ (0, 1]; N_e = max(2, round(ρ λ)) ≤ λ (:attr:`n_elite`).
      diagonal: fit only the diagonal of Σ (separable CEM).
    """

    n: int
    # None asks for the default λ, which __post_init__ resolves: the attribute is always an int
    popsize: int = None  # type: ignore[assignment]
    elite_fraction: float = 0.25
    diagonal: bool = False

    def __post_init__(self) -> None:
        _common.check_int("cem.Config", "n", self.n, 1)
        if self.popsize is None:
            object.__setattr__(self, "popsize", 4 * _common.default_popsize(int(self.n)))
        _common.check_int("cem.Config", "popsize", self.popsize, 2)
        object.__setattr__(self, "n", int(self.n))
        object.__setattr__(self, "popsize", int(self.popsize))
        _common.check_interval("cem.Config.elite_fraction", self.elite_fraction, 0.0, 1.0)
        _common.check_bool("cem.Config", "diagonal", self.diagonal)

    @property
    def n_elite(self) -> int:
        return min(self.popsize, max(2, round(self.elite_fraction * self.popsize)))


@pytree_dataclass
class Params:
    """Hyperparameters (scalars ()).

    Attributes:
      sigma0: initial standard deviation σ₀ > 0 (Σ₀ = σ₀² I).
      smoothing_mean: β_m ∈ (0, 1].
      smoothing_cov: β_Σ ∈ (0, 1].
      extra_noise: z₀ ≥ 0, variance added to Σ at generation 0.
      noise_decay: γ ∈ [0, 1], z_k = z₀ γᵏ.
    """

    sigma0: jax.Array
    smoothing_mean: jax.Array
    smoothing_cov: jax.Array
    extra_noise: jax.Array
    noise_decay: jax.Array


State = _common.GaussianState  # CEM iterate: mean (n,), cov (n, n), chol (n, n), generation ()


def default_params(config: Config, **overrides: ArrayLike) -> Params:
    """σ₀ = 1, β_m = 1, β_Σ = 0.3, z₀ = 0, γ = 0.9 (module docstring); ``overrides`` replace fields."""
    del config
    f = _common.scalar
    defaults = Params(
        sigma0=f(1.0), smoothing_mean=f(1.0), smoothing_cov=f(0.3), extra_noise=f(0.0), noise_decay=f(0.9)
    )
    return base.params_with(defaults, **overrides)


def _check_params(params: Params) -> None:
    base.check_sigma(params.sigma0, "params.sigma0")
    _common.check_interval("params.smoothing_mean", params.smoothing_mean, 0.0, 1.0)
    _common.check_interval("params.smoothing_cov", params.smoothing_cov, 0.0, 1.0)
    _common.check_nonnegative("params.extra_noise", params.extra_noise)
    _common.check_interval("params.noise_decay", params.noise_decay, 0.0, 1.0, low_open=False)


def start(key: Key, mean: jax.Array, config: Config, params: Params) -> State:
    """m = ``mean`` (n,), Σ = σ₀² I.

    Raises:
      ValueError: a concrete hyperparameter out of range.
    """
    del key
    _check_params(params)
    return _common.isotropic_gaussian(mean, params.sigma0)


def ask(key: Key, state: State, config: Config, params: Params) -> tuple[jax.Array, State]:
    """λ samples m + L z, z ~ N(0, I). Returns (samples (λ, n), state unchanged)."""
    del params
    return _common.sample_gaussian(key, state, config.popsize), state


def update(state: State, samples: jax.Array, told: base.Fitness, config: Config, p: Params) -> tuple[State, Metrics]:
    """Refit mean and covariance to the elites (module docstring).

    Args:
      samples: (λ, n); told: the costs (λ,) (``clean``: non-finite → worst).

    Returns:
      (state, metrics ``sigma`` (√ mean diag Σ), ``elite_cost`` (worst elite cost)).
    """
    dtype = state.mean.dtype
    clean = told.clean
    order = jnp.argsort(clean, stable=True)
    elite = samples[order[: config.n_elite]]
    m_hat = jnp.mean(elite, axis=0)
    centered = elite - m_hat[None, :]
    cov_hat = centered.T @ centered / config.n_elite
    if config.diagonal:
        cov_hat = jnp.diag(jnp.diag(cov_hat))
    extra = p.extra_noise * p.noise_decay ** state.generation.astype(dtype)
    mean = p.smoothing_mean * m_hat + (1 - p.smoothing_mean) * state.mean
    cov = p.smoothing_cov * cov_hat + (1 - p.smoothing_cov) * state.cov + extra * jnp.eye(config.n, dtype=dtype)
    cov = 0.5 * (cov + cov.T)
    new = _common.refit_gaussian(state, mean, cov)
    metrics = dict(
        sigma=jnp.sqrt(jnp.mean(jnp.diag(cov))),
        elite_cost=clean[order[config.n_elite - 1]],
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
