"""PGPE: policy gradients with parameter-based exploration (Sehnke et al. 2010), symmetric sampling.

Thesis Ch. 9 Sec. 9.3.1.2 (spec §1.3.2): a diagonal Gaussian search distribution
p(w | θ) = N(w | μ, diag σ²) over the parameters, explored once per episode, and the
likelihood-ratio gradient ∇_θ J = Σ_j ∇_θ log p(w_j | θ) R_j ("the equivalent of REINFORCE"
for episode-based exploration).

Notation: n dimension; P = λ/2 pairs; ε_j ~ N(0, diag σ²); costs c⁺_j = C(μ + ε_j),
c⁻_j = C(μ − ε_j), c̄_j = (c⁺_j + c⁻_j)/2; b the baseline (moving average of the generation's
mean cost); c* the best cost seen so far; α_μ, α_σ learning rates. Rewards r = −c.

**Symmetric sampling** (Sehnke et al. 2010): the samples are the pairs μ ± ε_j
(rows 0 … P−1 are μ + ε_j, rows P … 2P−1 are μ − ε_j), and the gradient estimates are

  Δμ = (1/P) Σ_j ε_j (r⁺_j − r⁻_j)/2 = (1/P) Σ_j ε_j (c⁻_j − c⁺_j)/2
  Δσ = (1/P) Σ_j (r̄_j − b) (ε_j² − σ²)/σ = (1/P) Σ_j (b − c̄_j) (ε_j² − σ²)/σ

(the likelihood-ratio gradients of spec §1.3.2 multiplied by σ², the symmetric form needs no
baseline for μ). **Reward normalisation** (Sehnke et al. 2010; ``normalize=True``,
the default) divides by the distance to the best reward m = −c* seen so far:

  Δμ = (1/P) Σ_j ε_j (c⁻_j − c⁺_j) / (c⁺_j + c⁻_j − 2c*)     (each ratio in [−1, 1])
  Δσ = (1/P) Σ_j (b − c̄_j)/(b − c*) · (ε_j² − σ²)/σ

and the parameters ascend: μ ← μ + α_μ Δμ, σ ← max(σ + α_σ Δσ, σ_min) (optax: the descent of
the cost gradient −Δ, with ``optimizer="sgd"`` exactly this step).

Choices (**chosen**):

* Averages (not sums) over the pairs, so α_μ, α_σ do not depend on λ; defaults α_μ = 1,
  α_σ = 0.2. Sehnke et al. use α_μ = 0.2, α_σ = 0.1 with normalisation but update after every
  pair; on a batch that is about their sum, i.e. P times the average (α_μ = 1 for the default
  P = 5 at n = 10; with normalisation a μ step is then at most one |ε|). Baseline decay 0.9
  (b ← 0.9 b + 0.1 mean c, initialised with the first generation's mean), σ₀ = 1,
  λ = 2⌈(4 + ⌊3 ln n⌋)/2⌉ (even). The baseline in the σ step is b before this generation's
  update.
* σ is floored at σ_min (``params.sigma_min``, default 10⁻⁸) so a large σ step cannot make it
  non-positive. Non-finite costs rank worst (``base.sanitize``; ``nonfinite``).
* ε_j is recovered from the told samples, ε_j = (w_j − w_{j+P})/2, so repaired or injected
  symmetric pairs are handled consistently.

References: F. Sehnke, C. Osendorfer, T. Rückstieß, A. Graves, J. Peters, J. Schmidhuber (2010),
Parameter-exploring policy gradients, Neural Networks 23(4); thesis Ch. 9 Sec. 9.3.1.2.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax.typing import ArrayLike

from mpjax._struct import config_dataclass, pytree_dataclass
from mpjax.search import _common, base
from mpjax.types import Key, Metrics

NAME = "pgpe"


@config_dataclass
class Config:
    """Static sizes and switches of PGPE.

    Attributes:
      n: dimension (≥ 1).
      popsize: λ = 2P (even, ≥ 2); ``None`` → 2⌈(4 + ⌊3 ln n⌋)/2⌉.
      normalize: Sehnke's reward normalisation (module docstring).
      optimizer: ``"sgd"`` (the paper's step) or ``"adam"``, for μ and σ alike.
    """

    n: int
    # None asks for the default λ, which __post_init__ resolves: the attribute is always an int
    popsize: int = None  # type: ignore[assignment]
    normalize: bool = True
    optimizer: str = "sgd"

    def __post_init__(self) -> None:
        _common.check_int("pgpe.Config", "n", self.n, 1)
        if self.popsize is None:
            d = _common.default_popsize(int(self.n))
            object.__setattr__(self, "popsize", d + d % 2)
        _common.check_int("pgpe.Config", "popsize", self.popsize, 2)
        if self.popsize % 2:
            raise ValueError(f"pgpe.Config.popsize={self.popsize!r} must be even (symmetric pairs μ ± ε)")
        object.__setattr__(self, "n", int(self.n))
        object.__setattr__(self, "popsize", int(self.popsize))
        _common.check_bool("pgpe.Config", "normalize", self.normalize)
        _common.check_choice("pgpe.Config", "optimizer", self.optimizer, _common.OPTIMIZERS)

    @property
    def pairs(self) -> int:
        return self.popsize // 2


@pytree_dataclass
class Params:
    """Hyperparameters (scalars (), or (n,) for ``sigma0``).

    Attributes:
      sigma0: initial standard deviations σ₀ > 0.
      lr_mean: α_μ > 0.
      lr_sigma: α_σ > 0.
      baseline_decay: moving-average factor of the baseline, in [0, 1).
      sigma_min: floor of σ, > 0.
    """

    sigma0: jax.Array
    lr_mean: jax.Array
    lr_sigma: jax.Array
    baseline_decay: jax.Array
    sigma_min: jax.Array


@pytree_dataclass
class State:
    """PGPE iterate.

    Attributes:
      mean: (n,) μ;  sigma: (n,) σ.
      baseline: () b;  best: () c*, the best cost so far.
      opt_mean, opt_sigma: optax states of the two steps.
      generation: () int32.
    """

    mean: jax.Array
    sigma: jax.Array
    baseline: jax.Array
    best: jax.Array
    opt_mean: object
    opt_sigma: object
    generation: jax.Array


def default_params(config: Config, **overrides: ArrayLike) -> Params:
    """σ₀ = 1, α_μ = 1, α_σ = 0.2, baseline decay 0.9, σ_min = 10⁻⁸ (module docstring); ``overrides`` replace fields."""
    del config
    f = _common.scalar
    return base.params_with(
        Params(sigma0=f(1.0), lr_mean=f(1.0), lr_sigma=f(0.2), baseline_decay=f(0.9), sigma_min=f(1e-8)), **overrides
    )


def start(key: Key, mean: jax.Array, config: Config, params: Params) -> State:
    """μ = ``mean`` (n,), σ = σ₀.

    Raises:
      ValueError: ``mean`` not (n,), σ₀ not () or (n,), or a concrete hyperparameter out of range.
    """
    del key
    base.check_sigma(params.sigma0, "params.sigma0")
    if jnp.ndim(params.sigma0) not in (0, 1) or (jnp.ndim(params.sigma0) == 1 and params.sigma0.shape != mean.shape):
        raise ValueError(f"params.sigma0 has shape {jnp.shape(params.sigma0)}; expected () or (n={config.n},)")
    _common.check_positive("params.lr_mean", params.lr_mean)
    _common.check_positive("params.lr_sigma", params.lr_sigma)
    _common.check_interval("params.baseline_decay", params.baseline_decay, 0.0, 1.0, low_open=False)
    if not isinstance(params.baseline_decay, jax.core.Tracer) and float(params.baseline_decay) >= 1.0:
        raise ValueError(f"params.baseline_decay={float(params.baseline_decay)!r} must be < 1")
    _common.check_positive("params.sigma_min", params.sigma_min)
    dtype = mean.dtype
    sigma = jnp.broadcast_to(jnp.asarray(params.sigma0, dtype), mean.shape)
    return State(
        mean=mean,
        sigma=sigma,
        baseline=jnp.zeros((), dtype),
        best=jnp.asarray(jnp.inf, dtype),
        opt_mean=_common.optimizer(config.optimizer, 1.0).init(mean),
        opt_sigma=_common.optimizer(config.optimizer, 1.0).init(sigma),
        generation=jnp.zeros((), jnp.int32),
    )


def ask(key: Key, state: State, config: Config, params: Params) -> tuple[jax.Array, State]:
    """Symmetric samples: rows μ + ε_j, then rows μ − ε_j, ε_j ~ N(0, diag σ²).

    Returns:
      (samples (λ, n), state unchanged).
    """
    del params
    eps = state.sigma[None, :] * jax.random.normal(key, (config.pairs, config.n), state.mean.dtype)
    return jnp.concatenate([state.mean[None, :] + eps, state.mean[None, :] - eps]), state


def update(state: State, samples: jax.Array, told: base.Fitness, config: Config, p: Params) -> tuple[State, Metrics]:
    """One symmetric PGPE step (module docstring).

    Args:
      samples: (λ, n) in the layout of :func:`ask`; told: the costs (λ,) (``clean``:
        non-finite → worst).

    Returns:
      (state, metrics ``sigma`` (mean σ), ``baseline``, ``step_mean`` (‖Δμ step‖)).
    """
    dtype = state.mean.dtype
    clean = told.clean
    h = config.pairs
    x = samples
    eps = 0.5 * (x[:h] - x[h:])  # (P, n)
    c_plus, c_minus = clean[:h], clean[h:]
    c_bar = 0.5 * c_plus + 0.5 * c_minus  # = (c₊ + c₋)/2 exactly (halving is exact), without overflow
    # the costs' mean in units of an exact power of two (1 unless costs exceed 2¹⁰⁰): a sum of
    # costs near 1e38 would overflow to inf
    s_clean = _common.overflow_scale(clean)
    mean_clean = jnp.mean(clean / s_clean) * s_clean
    first = state.generation == 0
    b = jnp.where(first, mean_clean, state.baseline)
    best = jnp.minimum(state.best, jnp.min(clean))
    tiny = jnp.finfo(dtype).tiny
    if config.normalize:  # Sehnke et al. 2010, reward normalisation
        # ratios of cost differences: computed in units of an exact power of two s (1 unless
        # costs exceed 2¹⁰⁰), so that costs near 1e38 do not overflow c₊ + c₋ − 2b* to inf
        s = _common.overflow_scale(clean, b, best)
        cp, cm, cb, bs, best_s = c_plus / s, c_minus / s, c_bar / s, b / s, best / s
        coef_mu = (cm - cp) / jnp.maximum(cp + cm - 2 * best_s, tiny)
        coef_sigma = (bs - cb) / jnp.maximum(bs - best_s, tiny)
    else:  # Sehnke et al. 2010, symmetric sampling
        coef_mu = 0.5 * (c_minus - c_plus)
        coef_sigma = b - c_bar
    sigma = state.sigma
    ascent_mu = jnp.mean(coef_mu[:, None] * eps, axis=0)
    ascent_sigma = jnp.mean(coef_sigma[:, None] * (eps**2 - sigma[None, :] ** 2), axis=0) / sigma
    mean, opt_mean, step_mu = _common.descend(config.optimizer, p.lr_mean, -ascent_mu, state.opt_mean, state.mean)
    sigma, opt_sigma, _ = _common.descend(config.optimizer, p.lr_sigma, -ascent_sigma, state.opt_sigma, sigma)
    sigma = jnp.maximum(sigma, p.sigma_min)
    baseline = p.baseline_decay * b + (1 - p.baseline_decay) * mean_clean
    new = State(
        mean=mean,
        sigma=sigma,
        baseline=baseline,
        best=best,
        opt_mean=opt_mean,
        opt_sigma=opt_sigma,
        generation=state.generation,  # advanced by base.Method.tell
    )
    metrics = dict(sigma=jnp.mean(sigma), baseline=baseline, step_mean=jnp.linalg.norm(step_mu))
    return new, metrics


def center(state: State) -> jax.Array:
    """The mean μ (n,)."""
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
        spread=lambda state: state.sigma,
    )
)
init, tell = METHOD.init, METHOD.tell
