"""CMA-ES: the covariance matrix adaptation evolution strategy after Hansen's tutorial (2016).

Full covariance, weighted recombination, cumulative step-size adaptation (CSA), rank-one and
rank-μ covariance updates with the h_σ stall, active (negative-weight) CMA by default, and an
optional lazy eigendecomposition; one instance per call, ``jax.vmap`` for many runs.

Notation (Hansen 2016, "The CMA Evolution Strategy: A Tutorial", arXiv:1604.00772; the
equation numbers below are the tutorial's):

  n            search-space dimension;  λ population size;  μ = ⌊λ/2⌋ parents
  m ∈ ℝⁿ        mean;  σ > 0 step size;  C = B D² Bᵀ covariance (B orthogonal, D > 0 diagonal)
  z_k ~ N(0, I), y_k = B D z_k ~ N(0, C), x_k = m + σ y_k         (Eqs. 38–40)
  y_{i:λ}      the i-th best sample (smallest cost) of the generation
  w_i          recombination weights by rank, Σ_{i≤μ} w_i = 1, w_i ≤ 0 for i > μ    (Eq. 53)
  μ_eff        (Σ_{i≤μ} w_i)² / Σ_{i≤μ} w_i²                                  (Eq. 8)
  ⟨y⟩_w        Σ_{i≤μ} w_i y_{i:λ}                                             (Eq. 41)
  p_σ, p_c     conjugate and plain evolution paths;  g generation counter (0 at init)
  χ_n          E‖N(0, I)‖ = √2 Γ((n+1)/2) / Γ(n/2)

One generation (:func:`tell`), all from the distribution (m, σ, C, B, D) that sampled it:

  m   ← m + c_m σ ⟨y⟩_w                                                        (Eq. 42)
  p_σ ← (1 − c_σ) p_σ + √(c_σ(2 − c_σ) μ_eff) C^{−1/2} ⟨y⟩_w,  C^{−1/2} = B D⁻¹ Bᵀ   (Eq. 43)
  h_σ = [‖p_σ‖ / √(1 − (1 − c_σ)^{2(g+1)}) < (1.4 + 2/(n+1)) χ_n]             (below Eq. 47)
  p_c ← (1 − c_c) p_c + h_σ √(c_c(2 − c_c) μ_eff) ⟨y⟩_w                        (Eq. 45)
  w°_i = w_i · (1 if w_i ≥ 0 else n / ‖C^{−1/2} y_{i:λ}‖²)                    (Eq. 46)
  C   ← (1 + c₁ δ(h_σ) − c₁ − c_μ Σ_j w_j) C + c₁ p_c p_cᵀ + c_μ Σ_i w°_i y_{i:λ} y_{i:λ}ᵀ,
        δ(h_σ) = (1 − h_σ) c_c (2 − c_c)                                        (Eq. 47)
  σ   ← σ exp((c_σ / d_σ)(‖p_σ‖ / χ_n − 1))                                    (Eq. 44)
  B, D ← eigh(C)  (every generation, or every ``eigen_gap`` generations when lazy, §B.2)

Default constants (:func:`default_constants`) are **pycma's** (``cma`` ≥ 4.6,
``CMAParameters.set``, ``RecombinationWeights``, ``CMAAdaptSigmaCSA``), which refine the
tutorial's Table 1 (Eqs. 48–58) in a few places; each difference is noted:

  λ = 4 + ⌊3 ln n⌋,  μ = ⌊λ/2⌋,  w'_i = ln((λ+1)/2) − ln i                      (Eqs. 48, 49)
  w_i = w'_i / Σ_{j≤μ} w'_j (i ≤ μ);  for i > μ (active CMA)                    (Eqs. 50–53)
        w_i = w'_i / Σ_{j>μ}|w'_j| · min(1 + c₁/c_μ, 1 + 2μ⁻_eff/(μ_eff + 2), (1 − c₁ − c_μ)/(n c_μ))
  c_m = 1                                                                       (Eq. 54)
  c_σ = min(1/2, (μ_eff + 2) / (n + μ_eff + 3))      tutorial: (μ_eff+2)/(n+μ_eff+5)  (Eq. 55)
  d_σ = 1 + 2 max(0, a_n √((μ_eff − 1)/(n + 1)) − 1) + c_σ,  a_n = max(1, 3(1 − 2^{−n/9}))
                                                     tutorial: a_n = 1                (Eq. 55)
  c_c = (4 + μ_eff/n) / (n + 4 + 2μ_eff/n)                                          (Eq. 56)
  c₁  = min(1, λ/6) · 2 / ((n + 1.3)² + μ_eff)       tutorial: no min(1, λ/6)      (Eq. 57)
  c_μ = min(1 − c₁, 2 (1/4 + μ_eff − 2 + 1/μ_eff) / ((n + 2)² + μ_eff))
                                                     tutorial: no 1/4              (Eq. 58)

``Config(active=False)`` is the tutorial's positive-weights-only variant: w_i = 0 for i > μ
(so Σ_j w_j = 1 and C decays by 1 − c₁ − c_μ); c₁, c_μ, c_σ, d_σ, c_c are unchanged.

Choices where the texts are silent or differ (**chosen**):

* h_σ is the tutorial's test (pycma tests the squared norm, ‖p_σ‖²/(n(1 − (1−c_σ)^{2g})) <
  2 + 4/(n+1); the two thresholds on ‖p_σ‖ agree within 1 % for n ≤ 100).
* χ_n is the exact Gamma-function expectation (pycma tabulates exact values up to n = 101 and
  uses √n(1 − 1/(4n) + 1/(32n²)) above; the tutorial gives the 1/(21n²) approximation).
* C₀ = I (pycma multiplies its diagonal by exp(10⁻⁴ i / n) to break ties); σ₀ is the Params field
  ``sigma0`` (default 1; the thesis uses 0.05–0.1 on parameters scaled to [0, 1]); the initial
  mean is ``init``'s argument.
* Lazy eigendecomposition (tutorial §B.2, pycma's ``lazy_update_gap``): B, D are recomputed
  only when ``eigen_gap`` = ⌈1 / (10 n (c₁ + c_μ))⌉ generations have passed since the last one;
  sampling and C^{−1/2} use the last B, D meanwhile. ``Config.lazy_eigen=None`` (default)
  switches it on exactly when that gap exceeds 1 (n ≥ 88 at the default λ; e.g. a gap of 3 at
  n = 300); below, the gap is 1 and a ``lax.cond`` would only cost. It is a real branch when
  the generation counter is not batched — the case of ``jax.vmap(base.minimize)``, whose runs
  share the counter; if states are stacked by hand (a batched counter) vmap turns the cond
  into a select and both branches run, so set ``lazy_eigen=False`` there.
* Numerical safety: C is symmetrised at every update; eigenvalues of C are floored at
  max eig(C) · max(1/``max_condition``, ε_dtype) (so float32 runs cap the condition of C near
  8·10⁶); the log step change per generation is clipped to ±``max_delta_log_sigma`` (= 1, as
  pycma) and σ to [tiny, √max] of the dtype; the negative-weight Mahalanobis norm is floored at
  tiny. Flat fitness (the best cost equals the ⌈0.1 + λ/4⌉-th best, 0-based index, as in Hansen's
  cmaes.m and pycma): σ is multiplied by exp(0.2 + c_σ/d_σ) after the clipped step, metric
  ``flat_fitness``; without it σ random-walks on a plateau (measured on a constant objective,
  n = 10: σ 0.89 → 0.008 in 500 generations and back to 0.9 by 2000).
  Non-finite costs rank worst (:func:`mpjax.search.base.sanitize`, counted as metric
  ``nonfinite``). If an update would still produce a non-finite state (e.g. from non-finite
  samples), the previous distribution is kept and metric ``rejected`` is 1.
* ``Config.popsize`` is resolved to an int when the Config is made (so ``config.popsize`` is
  always λ); ``Config.replace(n=...)`` therefore keeps the old λ — construct a new Config.

References:
  N. Hansen (2016). The CMA Evolution Strategy: A Tutorial. arXiv:1604.00772.
  N. Hansen, S. D. Müller, P. Koumoutsakos (2003). Reducing the time complexity of the
    derandomized evolution strategy with covariance matrix adaptation (CMA-ES). Evol. Comput. 11(1).
  G. A. Jastrebski, D. V. Arnold (2006). Improving evolution strategies through active
    covariance matrix adaptation. IEEE CEC.
  N. Hansen et al., pycma (https://github.com/CMA-ES/pycma), the reference for the constants.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

from mpjax._struct import config_dataclass, pytree_dataclass
from mpjax.search import base, stopping
from mpjax.types import Key, Metrics

NAME = "cmaes"


def default_popsize(n: int) -> int:
    """λ = 4 + ⌊3 ln n⌋ (tutorial Eq. 48; pycma's ``popsize``)."""
    return 4 + int(3 * math.log(n))


def _check_int(name: str, value, minimum: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < minimum:
        raise ValueError(f"cmaes.Config.{name}={value!r} must be an integer ≥ {minimum}")


@config_dataclass
class Config:
    """Static sizes and switches of CMA-ES.

    Attributes:
      n: search-space dimension (≥ 1).
      popsize: λ (≥ 2); ``None`` → 4 + ⌊3 ln n⌋, resolved at construction.
      active: negative recombination weights in the C update (pycma's default); ``False``:
        the tutorial's positive-weights-only variant.
      lazy_eigen: update B, D only every ``Params.eigen_gap`` generations; ``None`` → on iff
        the default gap exceeds 1 (resolved at construction; module docstring).
    """

    n: int
    # None asks for the default λ, which __post_init__ resolves: the attribute is always an int
    popsize: int = None  # type: ignore[assignment]
    active: bool = True
    lazy_eigen: bool | None = None

    def __post_init__(self) -> None:
        _check_int("n", self.n, 1)
        if self.popsize is None:
            object.__setattr__(self, "popsize", default_popsize(int(self.n)))
        _check_int("popsize", self.popsize, 2)
        object.__setattr__(self, "n", int(self.n))
        object.__setattr__(self, "popsize", int(self.popsize))
        if not isinstance(self.active, bool | np.bool_):
            raise ValueError(f"cmaes.Config.active={self.active!r} must be True or False")
        if self.lazy_eigen is None:
            object.__setattr__(self, "lazy_eigen", bool(default_constants(self)["eigen_gap"] > 1))
        elif not isinstance(self.lazy_eigen, bool | np.bool_):
            raise ValueError(f"cmaes.Config.lazy_eigen={self.lazy_eigen!r} must be True, False or None")

    @property
    def mu(self) -> int:
        """μ = ⌊λ/2⌋, the number of positive weights."""
        return self.popsize // 2


@pytree_dataclass
class Params:
    """Strategy constants (all scalars () except ``weights`` (λ,)); sweep, vmap or override them.

    Attributes:
      sigma0: initial step size σ₀ > 0.
      weights: (λ,) recombination weights by rank (best first), Σ_{i≤μ} w_i = 1, w_i ≤ 0 beyond μ.
      mueff: μ_eff of the positive weights.
      c_m: learning rate of the mean.
      c_sigma, d_sigma: CSA cumulation and damping.
      c_c: cumulation of the rank-one path p_c.
      c_1, c_mu: rank-one and rank-μ learning rates.
      chi_n: E‖N(0, I_n)‖.
      hsig_factor: h_σ threshold factor 1.4 + 2/(n+1) (times χ_n).
      max_delta_log_sigma: clip of |Δ ln σ| per generation.
      max_condition: largest condition number allowed for C (eigenvalue floor).
      eigen_gap: int32 () generations between eigendecompositions when ``Config.lazy_eigen``.
    """

    sigma0: jax.Array
    weights: jax.Array
    mueff: jax.Array
    c_m: jax.Array
    c_sigma: jax.Array
    d_sigma: jax.Array
    c_c: jax.Array
    c_1: jax.Array
    c_mu: jax.Array
    chi_n: jax.Array
    hsig_factor: jax.Array
    max_delta_log_sigma: jax.Array
    max_condition: jax.Array
    eigen_gap: jax.Array


@pytree_dataclass
class State:
    """CMA-ES iterate.

    Attributes:
      mean: (n,) m;  sigma: () σ.
      C: (n, n) covariance;  B: (n, n) its eigenvectors (columns);  D: (n,) √eigenvalues, as of
        the last eigendecomposition.
      p_sigma, p_c: (n,) evolution paths.
      generation: int32 () number of completed ``tell`` calls g.
      eigen_generation: int32 () value of ``generation`` at the last eigendecomposition.
    """

    mean: jax.Array
    sigma: jax.Array
    C: jax.Array
    B: jax.Array
    D: jax.Array
    p_sigma: jax.Array
    p_c: jax.Array
    generation: jax.Array
    eigen_generation: jax.Array


def expected_norm(n: int) -> float:
    """χ_n = E‖N(0, I_n)‖ = √2 Γ((n+1)/2) / Γ(n/2), in float64."""
    return math.sqrt(2.0) * math.exp(math.lgamma((n + 1) / 2) - math.lgamma(n / 2))


def default_constants(config: Config) -> dict[str, np.ndarray | np.float64 | int]:
    """pycma's default constants for ``config`` in NumPy float64 (module docstring, Table 1).

    Returns:
      dict with ``weights`` (λ,), scalars ``mueff``, ``mueff_minus``, ``c_m``, ``c_sigma``,
      ``d_sigma``, ``c_c``, ``c_1``, ``c_mu``, ``chi_n``, ``hsig_factor`` and int ``eigen_gap``.
    """
    n, lam = config.n, config.popsize
    mu = lam // 2
    raw = np.array([math.log((lam + 1) / 2) - math.log(i) for i in range(1, lam + 1)])  # Eq. 49
    positive = raw[:mu] / raw[:mu].sum()
    mueff = 1.0 / np.sum(positive**2)  # Eq. 8 with Σ w⁺ = 1
    negative_raw = raw[mu:]
    neg_sum = -negative_raw.sum()
    mueff_minus = neg_sum**2 / np.sum(negative_raw**2) if neg_sum > 0 else 0.0

    c_sigma = min(0.5, (mueff + 2) / (n + mueff + 3))  # Eq. 55, pycma compute_cs
    damp_inner = max(1.0, 3.0 * (1 - 0.5 ** (n / 9)))  # pycma compute_damps (module constants 3, 9)
    d_sigma = 1 + 2 * max(0.0, damp_inner * math.sqrt((mueff - 1) / (n + 1)) - 1) + c_sigma  # Eq. 55
    c_c = (4 + mueff / n) / (n + 4 + 2 * mueff / n)  # Eq. 56
    c_1 = min(1.0, lam / 6) * 2 / ((n + 1.3) ** 2 + mueff)  # Eq. 57
    c_mu = min(1 - c_1, 2 * (0.25 + mueff - 2 + 1 / mueff) / ((n + 2) ** 2 + mueff))  # Eq. 58

    weights = np.zeros(lam)
    weights[:mu] = positive
    if config.active and neg_sum > 0:
        alpha = 1 + c_1 / c_mu  # Eq. 50: no decay of C, c₁ + c_μ Σ w = 0
        alpha = min(alpha, 1 + 2 * mueff_minus / (mueff + 2))  # Eq. 51
        alpha = min(alpha, (1 - c_1 - c_mu) / (n * c_mu))  # Eq. 52: C stays positive definite
        weights[mu:] = negative_raw / neg_sum * alpha  # Eq. 53
    eigen_gap = max(1, math.ceil(1.0 / (10 * n * (c_1 + c_mu))))
    return dict(
        weights=weights,
        mueff=np.float64(mueff),
        mueff_minus=np.float64(mueff_minus),
        c_m=np.float64(1.0),  # Eq. 54
        c_sigma=np.float64(c_sigma),
        d_sigma=np.float64(d_sigma),
        c_c=np.float64(c_c),
        c_1=np.float64(c_1),
        c_mu=np.float64(c_mu),
        chi_n=np.float64(expected_norm(n)),
        hsig_factor=np.float64(1.4 + 2 / (n + 1)),
        eigen_gap=eigen_gap,
    )


def default_params(config: Config, **overrides: ArrayLike) -> Params:
    """Default :class:`Params` (pycma's constants, computed in float64, stored in JAX's float
    dtype; σ₀ = 1); ``overrides`` replace fields, e.g. ``default_params(config, sigma0=0.3)``.

    Raises:
      ValueError: an unknown field, or ``sigma0`` not positive and finite.
    """
    c = default_constants(config)
    f = lambda v: jnp.asarray(v, dtype=jnp.result_type(float))  # noqa: E731
    defaults = Params(
        sigma0=f(1.0),
        weights=f(c["weights"]),
        mueff=f(c["mueff"]),
        c_m=f(c["c_m"]),
        c_sigma=f(c["c_sigma"]),
        d_sigma=f(c["d_sigma"]),
        c_c=f(c["c_c"]),
        c_1=f(c["c_1"]),
        c_mu=f(c["c_mu"]),
        chi_n=f(c["chi_n"]),
        hsig_factor=f(c["hsig_factor"]),
        max_delta_log_sigma=f(1.0),
        max_condition=f(1e14),
        eigen_gap=jnp.asarray(c["eigen_gap"], jnp.int32),
    )
    params = base.params_with(defaults, **overrides)
    base.check_sigma(params.sigma0, "sigma0")
    return params


def start(key: Key, mean: jax.Array, config: Config, params: Params) -> State:
    """Initial state: m = ``mean``, σ = ``params.sigma0``, C = B = I, D = 1, zero paths.

    Args:
      key: unused (the protocol's signature; CMA-ES starts deterministically).
      mean: (n,) initial mean (validated by the base); its float dtype is the state's dtype.

    Raises:
      ValueError: a concrete ``params.sigma0`` ≤ 0 / non-finite.
    """
    del key
    base.check_sigma(params.sigma0, "params.sigma0")
    dtype, n = mean.dtype, config.n
    zeros = jnp.zeros((n,), dtype)
    eye = jnp.eye(n, dtype=dtype)
    return State(
        mean=mean,
        sigma=jnp.asarray(params.sigma0, dtype),
        C=eye,
        B=eye,
        D=jnp.ones((n,), dtype),
        p_sigma=zeros,
        p_c=zeros,
        generation=jnp.zeros((), jnp.int32),
        eigen_generation=jnp.zeros((), jnp.int32),
    )


def ask(key: Key, state: State, config: Config, params: Params) -> tuple[jax.Array, State]:
    """Sample λ candidates x_k = m + σ B D z_k, z_k ~ N(0, I) (Eqs. 38–40).

    Returns:
      (samples (λ, n), state unchanged).
    """
    del params
    z = jax.random.normal(key, (config.popsize, config.n), state.mean.dtype)
    y = (z * state.D[None, :]) @ state.B.T  # Eq. 39: y = B D z
    return state.mean[None, :] + state.sigma * y, state  # Eq. 40


def _decompose(C: jax.Array, max_condition: jax.Array) -> tuple[jax.Array, jax.Array]:
    """B, D of a symmetric C with eigenvalues floored at max eig · max(1/max_condition, ε)."""
    d2, B = jnp.linalg.eigh(C)
    floor = jnp.max(d2) * jnp.maximum(1.0 / max_condition, jnp.finfo(C.dtype).eps)
    return B, jnp.sqrt(jnp.maximum(d2, floor))


def update(state: State, samples: jax.Array, told: base.Fitness, config: Config, p: Params) -> tuple[State, Metrics]:
    """One CMA-ES generation from the samples (λ, n) and their costs (λ,) (module docstring).

    Non-finite costs rank worst (``told.clean``). The samples need not come from :func:`ask`
    (repaired or injected samples are fine); y_k = (x_k − m)/σ is recomputed from them.

    Returns:
      (new state, metrics): ``sigma`` (new σ), ``hsig`` (0/1), ``condition`` (condition
      number of C from the current D), ``rejected`` (1 when a non-finite update was
      discarded), ``eigen_updated`` (0/1), ``flat_fitness`` (1 when the best and the
      ⌈0.1 + λ/4⌉-th best costs were equal and σ was raised, module docstring).
    """
    lam, n = config.popsize, config.n
    dt = state.mean.dtype
    m, sigma, B, D = state.mean, state.sigma, state.B, state.D
    clean = told.clean

    order = jnp.argsort(clean, stable=True)
    w = jnp.zeros((lam,), dt).at[order].set(p.weights)  # each sample's weight by its rank
    w_pos = jnp.maximum(w, 0.0)
    y = (samples - m[None, :]) / sigma  # y_k ~ N(0, C)
    u = (y @ B) / D[None, :]  # rows D⁻¹ Bᵀ y_k: C^{−1/2} y_k in the eigenbasis

    y_w = w_pos @ y  # Eq. 41
    mean = m + p.c_m * sigma * y_w  # Eq. 42
    cs = p.c_sigma
    p_sigma = (1 - cs) * state.p_sigma + jnp.sqrt(cs * (2 - cs) * p.mueff) * (B @ (w_pos @ u))  # Eq. 43
    ps_norm = jnp.linalg.norm(p_sigma)
    g1 = (state.generation + 1).astype(dt)
    hsig = ps_norm / jnp.sqrt(1 - (1 - cs) ** (2 * g1)) < p.hsig_factor * p.chi_n  # h_σ, below Eq. 47
    h = hsig.astype(dt)
    cc = p.c_c
    p_c = (1 - cc) * state.p_c + h * jnp.sqrt(cc * (2 - cc) * p.mueff) * y_w  # Eq. 45

    tiny = jnp.finfo(dt).tiny
    maha2 = jnp.sum(u * u, axis=1)
    # Eq. 46. A sample at the mean (‖C^{-1/2} y‖ = 0: an injected one, or a non-finite sample
    # that base.Method.tell replaced by the mean) adds nothing: its term w° y yᵀ → 0 as y → 0
    # (y yᵀ/‖C^{-1/2} y‖² is bounded by C's largest eigenvalue), where w·n/tiny · 0 was −inf·0 = NaN
    w_circ = jnp.where(w >= 0, w, jnp.where(maha2 > 0, w * n / jnp.maximum(maha2, tiny), 0.0))
    delta = (1 - h) * cc * (2 - cc)
    decay = 1 + p.c_1 * delta - p.c_1 - p.c_mu * jnp.sum(p.weights)
    rank_mu = (y * w_circ[:, None]).T @ y
    C = decay * state.C + p.c_1 * jnp.outer(p_c, p_c) + p.c_mu * rank_mu  # Eq. 47
    C = 0.5 * (C + C.T)

    log_step = (cs / p.d_sigma) * (ps_norm / p.chi_n - 1)  # Eq. 44
    log_step = jnp.clip(log_step, -p.max_delta_log_sigma, p.max_delta_log_sigma)
    # flat fitness (Hansen's cmaes.m and pycma): the best cost equals the ⌈0.1 + λ/4⌉-th best,
    # so the ranking carries no information and σ would random-walk (on a constant objective
    # it drifts over decades); σ grows by exp(0.2 + c_σ/d_σ) instead, counted as flat_fitness
    flat = stopping.flat_fitness(clean[order])
    log_step = log_step + jnp.where(flat, 0.2 + cs / p.d_sigma, 0.0)
    new_sigma = jnp.clip(sigma * jnp.exp(log_step), tiny, jnp.sqrt(jnp.finfo(dt).max))

    generation = state.generation + 1
    if config.lazy_eigen:
        due = generation - state.eigen_generation >= p.eigen_gap
        B_new, D_new = jax.lax.cond(due, lambda C: _decompose(C, p.max_condition), lambda C: (B, D), C)
    else:
        due = jnp.ones((), bool)
        B_new, D_new = _decompose(C, p.max_condition)

    candidate = State(
        mean=mean,
        sigma=new_sigma,
        C=C,
        B=B_new,
        D=D_new,
        p_sigma=p_sigma,
        p_c=p_c,
        generation=generation,
        eigen_generation=jnp.where(due, generation, state.eigen_generation),
    )
    # 0·v is 0 for finite v and NaN for ±inf/NaN, so one finite sum checks everything (no overflow)
    probe = sum(jnp.sum(v * 0) for v in (mean, C, B_new, D_new, p_sigma, p_c)) + new_sigma * 0
    ok = jnp.isfinite(probe) & (jnp.min(D_new) > 0)
    new = jax.tree.map(lambda a, b: jnp.where(ok, a, b), candidate, state)
    # the counters advance even for a rejected update (B, D then stay those of the kept C), so
    # they never depend on the data and stay unbatched under vmap (the lazy cond stays a branch)
    new = new.replace(generation=generation, eigen_generation=candidate.eigen_generation)
    metrics = {
        "sigma": new.sigma,
        "hsig": h,
        "condition": (jnp.max(new.D) / jnp.min(new.D)) ** 2,
        "rejected": (~ok).astype(jnp.int32),
        "eigen_updated": (due & ok).astype(jnp.int32),
        "flat_fitness": flat.astype(jnp.int32),
    }
    return new, metrics


def center(state: State) -> jax.Array:
    """The current solution estimate, the mean m (n,)."""
    return state.mean


def spread(state: State) -> jax.Array:
    """(n,) σ · max(|p_c|, √diag C), pycma's ``tolx`` measure of each coordinate's scale."""
    return state.sigma * jnp.maximum(jnp.abs(state.p_c), jnp.sqrt(jnp.diag(state.C)))


def condition(state: State) -> jax.Array:
    """() the condition number of C from the current D (pycma ``tolconditioncov``)."""
    return (jnp.max(state.D) / jnp.min(state.D)) ** 2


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
        spread=spread,
        condition=condition,
    )
)
init, tell = METHOD.init, METHOD.tell
