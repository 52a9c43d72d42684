r"""Variational inference for policy search (VIP): thesis Ch. 10, Algorithm 3, as one jitted update.

G. Neumann (2011), Variational inference for policy search in changing situations, ICML;
thesis Ch. 10 (spec part 4 §2). A hierarchical policy π(w | s₀) over the parameters w of a
movement primitive, for situations s₀, is re-estimated for every new situation s₀ₜ from the
agent's history H = {⟨s₀ᵢ, wᵢ, Cᵢ⟩} (the last N triples, :class:`mpjax.search.contextual.History`).

Notation (spec §2.4): xᵢ = [s₀ᵢ; wᵢ] ∈ ℝᴰ (D = d_s + d_w), costs Cᵢ, weights vᵢ ∈ (0, 1]
(max vᵢ = 1), n_v = Σᵢ vᵢ, L outer and I inner iterations.

* Weighted estimates: m = Σ vᵢ xᵢ / n_v, S = Σ vᵢ (xᵢ − m)(xᵢ − m)ᵀ / n_v.
* Clamping prior on the mean, N(μ | μ₀, S₀) with μ₀ = [s₀ₜ; ½], S₀ = diag(S₀,ss, S₀,ww):
  μ = (S₀⁻¹ + S⁻¹)⁻¹ (S₀⁻¹ μ₀ + S⁻¹ m).
* Covariance with prior: Σ = (n_v S + α C₀) / (n_v + α), C₀ = k diag(σ²) + Σ_{j=1}^{l−1} c_j Σ_j.
* Reward transformation: p(R | s₀ᵢ, wᵢ) = exp(−(Cᵢ − V(s₀ᵢ))/ρ), V and ρ the conditional mean
  and standard deviation of a Gaussian cost model N([s₀; C]) fitted with the weights vᵢ;
  p_R(i) = vᵢ p(R | s₀ᵢ, wᵢ) (the thesis' modification: the previous weights, not the density).
* Effective samples: while Σᵢ p_R(i) / maxⱼ p_R(j) < n_act, p_R ← p_R^0.9.
* I-projection (Eq. 10.4): KL(q ‖ p_R) ≈ Σᵢ q̃ᵢ (log q̃ᵢ − log p̃ᵢ), q̃ = q/Z_q, p̃ = p_R/Z_p over
  the sample points, q(xᵢ) = N(xᵢ | μ, Σ), minimised over ω = {v, α, k, σ², c}; the M-step sets
  θ ← ω. The policy is the conditional π(w | s₀ₜ) of N(μ_L, Σ_L).

What this module adds to the thesis is speed: **one update (L × I iterations over the whole
history) is one jitted call**, with autodiff gradients instead of finite differences, a
fixed-capacity history (one compilation for every fill level) and no Python in the loops, so
it vmaps over independent trials and over situations (:func:`update`, :func:`step`).

Decisions on the open points of the texts (spec §6; **chosen** where the texts are silent)
-----------------------------------------------------------------------------------
Numbers refer to the list of spec §6.

* (10) Z_q = Σᵢ q(xᵢ), Z_p = Σᵢ p_R(i) over the valid history; S is normalised by n_v (the
  weighted ML covariance), as Σ's formula multiplying S by n_v implies.
* (11) "p_R(i) ≈ 0": the penalty replaces log p̃ᵢ wherever log p̃ᵢ < −P_z, i.e.
  log p̃ᵢ ← max(log p̃ᵢ, −P_z). It is continuous, enters only where p̃ᵢ < e^{−P_z} (exactly 0
  included, e.g. a sample whose previous weight underflowed) and scales as the thesis asks:
  densities of a D-dimensional Gaussian fall exponentially with D, so a threshold on log p̃
  that grows with D (10, 300, 10⁵) keeps marking the same samples. The clamp is applied to the
  normalised p̃ (Eq. 10.4's argument), after the effective-sample loop.
* (12) Positivity by logarithms: ω = (u, log α, log k, log σ², log c), vᵢ = exp(uᵢ − maxⱼ uⱼ)
  (so max v = 1 holds exactly). Initial values per update: u from Σ₀ (Algorithm 3), α₀ = 1,
  k₀ = 10⁻², σ₀² = 1, c_j = 1/(l − 1); ω is carried from one outer iteration to the next (warm
  start). Gradient descent: I = 10 steps along −∇ω KL with each block of ω (u, log α, log k,
  log σ², log c) scaled to a largest entry of 1 (``step_scaling="block"``, a positive
  block-diagonal scaling, so still a descent direction; ``"global"`` is −∇/‖∇‖_∞, in which the
  largest block dominates and the others barely move), each with a **grid line search** over the step sizes
  η_max·2⁻ʲ, j = 0 … K−1 (default η_max = 2, K = 10), evaluated in parallel; the best is taken if
  it lowers the KL, else ω stays (KL never increases). Gradients by autodiff (the thesis used
  finite differences); non-finite gradient entries are zeroed. The descent starts from the
  lowest-KL of a few candidates (:func:`_best_start`: the warm start, the weights p_R^γ, p_R
  localised around the best sample near s₀ₜ): a single Gaussian's I-projection has a local
  minimum that covers several modes of p_R (Fig. 10.1's target: KL 1.46 there, 0.60 on a mode),
  which gradient descent from a broad start does not leave. Measured on the cannon (4 trials,
  500 episodes, N = 200, median mean miss of the policy mean on the 20 test situations): warm
  start only 1.73 m; with the candidates 0.42 m (``"global"``) and 0.33 m (``"block"``); 30 inner
  iterations instead of 10 (global) 0.98 m.
* (13) C₀ sums the previous iterations' covariances Σ₁ … Σ_{l−1} of this update, j ≥ 1 as the
  formula prints; Σ₀ is used only for the initial weights (Algorithm 3's first line).
* (14) Priors in the scaled coordinates (situations and parameters in [0, 1]): S₀,ss = 10⁻⁶,
  S₀,ww = 10⁴; Σ₀ = diag(10⁻² (situation dims), 1 (parameter dims)). The thesis calls Σ₀
  "almost flat in the action space and state space" and the method "almost invariant" to it;
  we found it is not in the situation dimensions (measured on the cannon, 300 episodes,
  N = 200: with Σ₀,ss = 1 the policy mean at a test situation missed by 0.70 m with a policy
  std of 0.7 in [0, 1] units, with 10⁻² by 0.33 m and std 0.02). A flat Σ₀,ss makes the first
  weights global, so the cost model's residual std ρ is large, p_R nearly flat and the
  I-projection broad — a fixed point the later iterations do not leave. ``initial_state_var``
  sets it (1 restores the flat reading). ``prior="condition"`` (default) uses the
  limit S₀ → (0, ∞) exactly, μ_s = s₀ₜ, μ_w = m_w + S_ws S_ss⁻¹ (s₀ₜ − m_s) (the conditional
  mean of N(m, S) at s₀ₜ; see spec §6 (19)), which stays exact with a single sample or a constant
  situation; ``prior="clamp"`` evaluates the thesis' formula with the finite S₀ of ``Params``.
* (15) VIP-full learns σ² (``learn_variances=True``); VIP-diag keeps σ² = σ₀² = 1 fixed, so its
  diagonal prior is k·I with k learned.
* (16) The M-projection variant (``projection="M"``) runs the same machinery (cost model, V, ρ,
  n_act loop, L iterations, the Σ prior) but sets vᵢ = p̃_R(i)/maxⱼ p̃_R(j) — the weighted ML fit
  of p_R — with α, k, σ², c at their initial values (nothing is optimised). With L = 1, V = 0,
  ρ = 1, α → 0 and uniform initial weights it is RWR (tests).
* (18) :func:`step` draws one situation per policy estimate and executes B samples of π in it
  (the thesis: "30 samples from the currently estimated policy"); samples are clipped into
  [0, 1] before execution and stored clipped. An empty history samples the box uniformly.
* The n_act loop runs in log space (p^0.9 ↦ 0.9 log p on log p − max log p) and stops after
  ``max_flattening`` powers (default 200, 0.9²⁰⁰ ≈ 7·10⁻¹⁰) when fewer than n_act samples can
  carry weight (e.g. a history of fewer than n_act entries).
* ρ is floored at 10⁻⁶ (1 + |V̄|) (equal costs give ρ = 0); Σ_ss of the cost model and of the
  conditional gets a jitter of 10⁻⁶ (a constant situation, as in the single-force experiments).
* Non-finite costs are the worst valid cost + 1 (:func:`mpjax.search.contextual.clean_costs`),
  counted in metric ``nonfinite``; a non-finite KL candidate is rejected by the line search.

Shapes: N capacity, d_s situation size (0: a single situation), d_w parameter size,
D = d_s + d_w, B samples per estimate.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
from jax import lax
from jax.typing import ArrayLike

from mpjax import sharding
from mpjax._checks import check_bool, check_choice, check_int, check_nonnegative, check_positive
from mpjax._linalg import jittered_cholesky
from mpjax._struct import config_dataclass, pytree_dataclass
from mpjax.search import base, contextual
from mpjax.search._common import finite_or_zero, overflow_scale, scalar
from mpjax.search.contextual import History
from mpjax.types import Key, Metrics

PROJECTIONS = ("I", "M")
PRIORS = ("condition", "clamp")
_COV_JITTER = 1e-6  # on Σ_ss of the cost model and of the conditionals (scaled coordinates)
_RHO_FLOOR = 1e-6
STEP_SCALINGS = ("block", "global")


@config_dataclass
class Config:
    """Static sizes and switches of one VIP update.

    Attributes:
      situation_dim: d_s ≥ 0.
      param_dim: d_w ≥ 1.
      capacity: N ≥ 1, the history length the update reads.
      outer_iterations: L ≥ 1 (thesis: 10).
      inner_iterations: gradient steps per I-projection ≥ 0 (thesis: 10).
      projection: ``"I"`` (VIP) or ``"M"`` (the M-projection baseline).
      learn_variances: VIP-full (True) or VIP-diag (False).
      prior: ``"condition"`` or ``"clamp"`` (module docstring, (14)).
      baseline: V(s₀) from the cost model (False: V = 0).
      adaptive_temperature: ρ from the cost model (False: ρ = ``Params.temperature``).
      line_search: K ≥ 1 candidate step sizes.
      step_scaling: ``"block"`` (each block of ω scaled to a largest entry of 1) or ``"global"``
        (−∇/‖∇‖_∞); module docstring (12).
      max_flattening: cap of the n_act loop ≥ 0.
    """

    situation_dim: int
    param_dim: int
    capacity: int = 1000
    outer_iterations: int = 10
    inner_iterations: int = 10
    projection: str = "I"
    learn_variances: bool = False
    prior: str = "condition"
    baseline: bool = True
    adaptive_temperature: bool = True
    line_search: int = 10
    step_scaling: str = "block"
    max_flattening: int = 200

    def __post_init__(self) -> None:
        check_int("situation_dim", self.situation_dim, 0)
        check_int("param_dim", self.param_dim, 1)
        check_int("capacity", self.capacity, 1)
        check_int("outer_iterations", self.outer_iterations, 1)
        check_int("inner_iterations", self.inner_iterations, 0)
        check_choice("projection", self.projection, PROJECTIONS)
        check_choice("prior", self.prior, PRIORS)
        for name in ("learn_variances", "baseline", "adaptive_temperature"):
            check_bool(name, getattr(self, name))
        check_int("line_search", self.line_search, 1)
        check_choice("step_scaling", self.step_scaling, STEP_SCALINGS)
        check_int("max_flattening", self.max_flattening, 0)

    @property
    def dim(self) -> int:
        """D = d_s + d_w."""
        return self.situation_dim + self.param_dim


@pytree_dataclass
class Params:
    """Hyperparameters (scalars ()); the defaults are the module docstring's choices.

    Attributes:
      n_act: effective-sample threshold > 0 (thesis: 5 cannon and 2-link, 10 4-link).
      zero_penalty: P_z ≥ 0 (thesis: 10, 300, 10⁵).
      initial_var, initial_state_var: Σ₀ = diag(initial_state_var (situation dims), initial_var
        (parameter dims)) > 0.
      prior_state_var, prior_param_var: S₀,ss > 0 and S₀,ww > 0 (``prior="clamp"``).
      alpha, scale, variance: initial α > 0, k > 0 and σ² > 0 (σ² fixed in VIP-diag).
      temperature: ρ > 0 when ``adaptive_temperature`` is off.
      max_step: η_max > 0 of the line search.
    """

    n_act: jax.Array
    zero_penalty: jax.Array
    initial_var: jax.Array
    initial_state_var: jax.Array
    prior_state_var: jax.Array
    prior_param_var: jax.Array
    alpha: jax.Array
    scale: jax.Array
    variance: jax.Array
    temperature: jax.Array
    max_step: jax.Array


def default_params(config: Config, **overrides: ArrayLike) -> Params:
    """n_act = 5, P_z = 10, Σ₀ = diag(10⁻², 1), S₀ = (10⁻⁶, 10⁴), α₀ = 1, k₀ = 10⁻², σ₀² = 1, ρ = 1, η_max = 2."""
    del config
    f = scalar
    params = Params(
        n_act=f(5.0),
        zero_penalty=f(10.0),
        initial_var=f(1.0),
        initial_state_var=f(1e-2),
        prior_state_var=f(1e-6),
        prior_param_var=f(1e4),
        alpha=f(1.0),
        scale=f(1e-2),
        variance=f(1.0),
        temperature=f(1.0),
        max_step=f(2.0),
    )
    params = base.params_with(params, **overrides)
    check_params(params)
    return params


def check_params(params: Params) -> None:
    """``ValueError`` for a concrete hyperparameter out of range (traced values are not checked)."""
    positive = ("n_act", "initial_var", "initial_state_var", "prior_state_var", "prior_param_var", "alpha", "scale")
    for name in (*positive, "variance"):
        check_positive(f"params.{name}", getattr(params, name))
    check_positive("params.temperature", params.temperature)
    check_positive("params.max_step", params.max_step)
    check_nonnegative("params.zero_penalty", params.zero_penalty)


@pytree_dataclass
class Omega:
    """The variational parameters ω in their unconstrained (log) form.

    Attributes:
      u: (N,) log-weights (vᵢ = exp(uᵢ − max u) on valid slots).
      log_alpha, log_scale: () log α, log k.
      log_variance: (D,) log σ².
      log_c: (L,) log c_j of the previous covariances Σ_j (only j < l is used).
    """

    u: jax.Array
    log_alpha: jax.Array
    log_scale: jax.Array
    log_variance: jax.Array
    log_c: jax.Array


@pytree_dataclass
class Estimate:
    """The result of one update: the joint Gaussian and the conditional policy at s₀ₜ.

    Attributes:
      joint_mean: (D,) μ_L.
      joint_cov: (D, D) Σ_L.
      mean: (d_w,) mean of π(w | s₀ₜ).
      cov: (d_w, d_w) covariance of π(w | s₀ₜ).
      chol: (d_w, d_w) its lower Cholesky factor.
      weights: (N,) the final sample weights v (0 on invalid slots).
      empty: () bool, the history had no valid entry (the policy is the prior).
    """

    joint_mean: jax.Array
    joint_cov: jax.Array
    mean: jax.Array
    cov: jax.Array
    chol: jax.Array
    weights: jax.Array
    empty: jax.Array


# ---------------------------------------------------------------------------------------------
# The pieces of Algorithm 3


def weighted_gaussian(x: jax.Array, v: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Weighted mean and covariance of rows x (N, D) with weights v (N,) ≥ 0.

    Returns:
      (m (D,), S (D, D), n_v ()) with S normalised by n_v = Σ v (the weighted ML estimate).
    """
    n_v = jnp.sum(v)
    safe = jnp.maximum(n_v, jnp.finfo(x.dtype).tiny)
    m = (v @ x) / safe
    centered = x - m[None, :]
    s = (centered * v[:, None]).T @ centered / safe
    return m, 0.5 * (s + s.T), n_v


def prior_mean(situation: jax.Array, config: Config) -> jax.Array:
    """μ₀ = [s₀ₜ; ½] (D,): the clamped situation and the centre of the parameter box."""
    return jnp.concatenate([situation, jnp.full((config.param_dim,), 0.5, situation.dtype)])


def clamped_mean(m: jax.Array, s: jax.Array, situation: jax.Array, config: Config, params: Params) -> jax.Array:
    """μ of the clamping prior N(μ | [s₀ₜ; ½], S₀) combined with the weighted estimate (m, S).

    ``prior="clamp"``: μ = μ₀ + S₀ (S₀ + S)⁻¹ (m − μ₀), which equals (S₀⁻¹ + S⁻¹)⁻¹ (S₀⁻¹ μ₀ + S⁻¹ m)
    and needs no inverse of S. ``prior="condition"``: its limit S₀ → (0, ∞), the conditional
    mean of N(m, S) at s₀ₜ. Returns (D,).
    """
    d_s, dtype = config.situation_dim, m.dtype
    if config.prior == "condition":
        w_mean, _ = contextual.conditional(m, s, situation, _COV_JITTER)
        return jnp.concatenate([situation, w_mean])
    mu0 = prior_mean(situation, config)
    s0 = jnp.concatenate(
        [jnp.full((d_s,), params.prior_state_var, dtype), jnp.full((config.param_dim,), params.prior_param_var, dtype)]
    )
    return mu0 + s0 * jnp.linalg.solve(jnp.diag(s0) + s, m - mu0)


def cost_model(
    situations: jax.Array, costs: jax.Array, v: jax.Array, config: Config, params: Params
) -> tuple[jax.Array, jax.Array]:
    """V(s₀ᵢ) (N,) and ρ () of the Gaussian cost model N([s₀; C]) fitted with weights v (spec §2.4.3).

    V is the conditional mean of C given s₀ᵢ (0 without ``baseline``), ρ the conditional
    standard deviation (``Params.temperature`` without ``adaptive_temperature``).
    """
    z = jnp.concatenate([situations, costs[:, None]], axis=1)
    mean, cov, _ = weighted_gaussian(z, v)
    d_s = config.situation_dim
    if d_s:
        s_ss = cov[:d_s, :d_s] + _COV_JITTER * jnp.eye(d_s, dtype=cov.dtype)
        gain = jnp.linalg.solve(s_ss, cov[:d_s, d_s])  # Σ_ss⁻¹ Σ_sC
        value = mean[d_s] + (situations - mean[None, :d_s]) @ gain
        var = cov[d_s, d_s] - cov[d_s, :d_s] @ gain
    else:
        value = jnp.broadcast_to(mean[0], costs.shape)
        var = cov[0, 0]
    floor = _RHO_FLOOR * (1.0 + jnp.abs(mean[d_s]))
    rho = jnp.maximum(jnp.sqrt(jnp.maximum(var, 0.0)), floor)
    if not config.baseline:
        value = jnp.zeros_like(value)
    if not config.adaptive_temperature:
        rho = params.temperature
    return value, rho


def flatten_to_effective(log_p: jax.Array, valid: jax.Array, n_act: jax.Array, max_iterations: int):
    """p ← p^0.9 until Σ p / max p ≥ n_act (spec §2.4.3), in log space.

    Args:
      log_p: (N,) log p_R (−∞ allowed); valid: (N,) mask.

    Returns:
      (log p normalised to max 0 on the valid slots (N,), powers applied () int32,
      effective samples Σ p / max p ()).
    """
    top = jnp.max(jnp.where(valid, log_p, -jnp.inf))
    top = jnp.where(jnp.isfinite(top), top, 0.0)
    log_p = jnp.where(valid, log_p - top, -jnp.inf)

    def effective(lp):
        return jnp.sum(jnp.exp(lp))

    def cond(carry):
        lp, i = carry
        return (effective(lp) < n_act) & (i < max_iterations)

    def body(carry):
        lp, i = carry
        return 0.9 * lp, i + 1  # (p / max p)^0.9; −∞ stays −∞ (p = 0 stays 0)

    log_p, count = lax.while_loop(cond, body, (log_p, jnp.zeros((), jnp.int32)))
    return log_p, count, effective(log_p)


def _log_normalise(log_x: jax.Array, valid: jax.Array) -> jax.Array:
    """log x − log Σ_valid x, finite on the valid slots (invalid slots get 0 before the sum, so
    no −∞ enters a gradient)."""
    safe = jnp.where(valid, log_x, 0.0)
    return safe - jax.nn.logsumexp(safe, b=valid.astype(safe.dtype))


def penalised_target(log_p: jax.Array, valid: jax.Array, zero_penalty: jax.Array) -> jax.Array:
    """log p̃ᵢ = log(p_R(i)/Z_p), replaced by −P_z wherever it is below −P_z (p_R ≈ 0, including
    p_R = 0; module docstring (11)). Args: log_p (N,) (−∞ allowed), valid (N,). Returns (N,)."""
    finite = valid & jnp.isfinite(log_p)
    log_target = jnp.maximum(_log_normalise(log_p, finite), -zero_penalty)
    return jnp.where(finite, log_target, -zero_penalty)


def q_gaussian(
    omega: Omega,
    x: jax.Array,
    valid: jax.Array,
    situation: jax.Array,
    previous: jax.Array,
    available: jax.Array,
    config: Config,
    params: Params,
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """(μ (D,), Σ (D, D), v (N,)) of the sample-oriented parametrisation ω (spec §2.4.2).

    Args:
      previous: (L, D, D) the covariances Σ_j of earlier outer iterations (slot j − 1 holds Σ_j).
      available: (L,) bool, which slots of ``previous`` enter C₀.
    """
    dtype = x.dtype
    top = jnp.max(jnp.where(valid, omega.u, -jnp.inf))
    v = jnp.where(valid, jnp.exp(jnp.where(valid, omega.u - top, 0.0)), 0.0)
    m, s, n_v = weighted_gaussian(x, v)
    mu = clamped_mean(m, s, situation, config, params)
    log_var = (
        omega.log_variance if config.learn_variances else jnp.log(params.variance) * jnp.ones_like(omega.log_variance)
    )
    c = jnp.where(available, jnp.exp(omega.log_c), 0.0)
    c0 = jnp.exp(omega.log_scale) * jnp.diag(jnp.exp(log_var)) + jnp.einsum("j,jab->ab", c, previous)
    alpha = jnp.exp(omega.log_alpha)
    sigma = (n_v * s + alpha * c0) / (n_v + alpha)
    # a relative jitter keeps the Cholesky factor of a (nearly) singular Σ finite
    sigma = sigma + 100 * jnp.finfo(dtype).eps * (jnp.trace(sigma) / x.shape[1]) * jnp.eye(x.shape[1], dtype=dtype)
    return mu, 0.5 * (sigma + sigma.T), v


def log_density(x: jax.Array, mean: jax.Array, cov: jax.Array) -> jax.Array:
    """log N(xᵢ | μ, Σ) up to the constant −D/2 log 2π: (N,)."""
    chol = jnp.linalg.cholesky(cov)
    z = jax.scipy.linalg.solve_triangular(chol, (x - mean[None, :]).T, lower=True)
    return -0.5 * jnp.sum(z**2, axis=0) - jnp.sum(jnp.log(jnp.diag(chol)))


def i_projection_kl(
    omega: Omega,
    x: jax.Array,
    valid: jax.Array,
    log_target: jax.Array,
    situation: jax.Array,
    previous: jax.Array,
    available: jax.Array,
    config: Config,
    params: Params,
) -> jax.Array:
    """Eq. 10.4, KL(q ‖ p_R) ≈ Σᵢ q̃ᵢ (log q̃ᵢ − log p̃ᵢ) over the valid samples ().

    Args:
      log_target: (N,) log p̃ᵢ, normalised and already clamped at −P_z.
    """
    mu, sigma, _ = q_gaussian(omega, x, valid, situation, previous, available, config, params)
    log_q = _log_normalise(log_density(x, mu, sigma), valid)
    q = jnp.where(valid, jnp.exp(log_q), 0.0)
    return jnp.sum(jnp.where(valid, q * (log_q - log_target), 0.0))


def _descend(objective: Callable[[Omega], jax.Array], omega: Omega, config: Config, params: Params):
    """I gradient steps with a grid line search (module docstring (12)); returns (ω, final KL)."""
    dtype = omega.log_alpha.dtype
    steps = params.max_step * 0.5 ** jnp.arange(config.line_search, dtype=dtype)

    def move(o: Omega, direction: Omega, eta: jax.Array) -> Omega:
        return jax.tree.map(lambda a, d: a + eta * d, o, direction)

    def body(carry, _):
        o, value = carry
        grad = jax.tree.map(finite_or_zero, jax.grad(objective)(o))
        if not config.learn_variances:
            grad = dataclasses.replace(grad, log_variance=jnp.zeros_like(grad.log_variance))
        tiny = jnp.finfo(dtype).tiny
        norm = jnp.max(jnp.stack([jnp.max(jnp.abs(g)) for g in jax.tree.leaves(grad)]))
        if config.step_scaling == "block":
            # each block of ω (the weights u, log α, log k, log σ², log c) scaled to a largest
            # entry of 1: a positive block-diagonal scaling of −∇, so still a descent direction
            direction = jax.tree.map(lambda g: -g / jnp.maximum(jnp.max(jnp.abs(g)), tiny), grad)
        else:
            direction = jax.tree.map(lambda g: -g / jnp.maximum(norm, tiny), grad)
        trial = jax.vmap(lambda eta: objective(move(o, direction, eta)))(steps)
        trial = jnp.where(jnp.isfinite(trial), trial, jnp.inf)
        best = jnp.argmin(trial)
        better = trial[best] < value
        eta = jnp.where(better & (norm > 0), steps[best], 0.0)
        return (move(o, direction, eta), jnp.where(better, trial[best], value)), None

    start = objective(omega)
    start = jnp.where(jnp.isfinite(start), start, jnp.inf)
    (omega, value), _ = lax.scan(body, (omega, start), None, length=config.inner_iterations)
    return omega, value


_SHARPENING = (1.0, 2.0, 4.0, 8.0)  # start candidates v ∝ p_R^γ of the I-projection's descent
_NEARBY = 0.5  # "near s₀ₜ": the best sample's situation weighted by N(s | s₀ₜ, (b·σ)²), b this
_LOCALITY = (0.5, 0.25)  # start candidates v ∝ p_R · N(x | x_b, (b·σ)²), b of these


def _best_start(
    objective: Callable[[Omega], jax.Array],
    omega: Omega,
    log_p: jax.Array,
    x: jax.Array,
    valid: jax.Array,
    situation: jax.Array,
    situation_dim: int,
) -> Omega:
    """The descent's start: the lowest-KL candidate (module docstring (12)).

    Candidates: the warm start ω, the weights v ∝ p_R^γ (γ ∈ :data:`_SHARPENING`) and p_R localised
    around x_b = [s₀ₜ; w_b], w_b the parameters of the best sample near s₀ₜ,
    v ∝ p_R · exp(−½ Σ_d ((x_d − x_b,d)/(b σ_d))²) with σ_d the spread of the p_R-weighted samples
    (b ∈ :data:`_LOCALITY`): a single Gaussian's I-projection has a local
    minimum covering several modes of p_R, which a start inside one mode avoids. α, k, σ², c are
    the warm start's.
    """
    finite = valid & jnp.isfinite(log_p)
    safe = jnp.where(finite, log_p, -1e30)
    weight = jnp.where(finite, jnp.exp(safe - jnp.max(safe)), 0.0)
    _, spread, _ = weighted_gaussian(x, weight)
    std = jnp.sqrt(jnp.maximum(jnp.diag(spread), jnp.finfo(x.dtype).eps))
    # localise around the best sample near s₀ₜ, in the situation at s₀ₜ itself: a start around a
    # sample of another situation would make the clamped conditional extrapolate
    in_params = jnp.arange(x.shape[1]) >= situation_dim
    anchor = jnp.concatenate([situation, jnp.zeros((x.shape[1] - situation_dim,), x.dtype)])
    scaled = (x - anchor[None, :]) / std[None, :]
    situation_distance = jnp.sum(jnp.where(in_params[None, :], 0.0, scaled**2), axis=1)
    nearby_best = x[jnp.argmax(safe - 0.5 * situation_distance / _NEARBY**2)]
    best_x = jnp.where(in_params, nearby_best, anchor)
    distance = jnp.sum(((x - best_x[None, :]) / std[None, :]) ** 2, axis=1)
    candidates = [gamma * safe for gamma in _SHARPENING] + [safe - 0.5 * distance / b**2 for b in _LOCALITY]
    starts = [omega] + [dataclasses.replace(omega, u=jnp.where(finite, u, -1e30)) for u in candidates]
    stacked = jax.tree.map(lambda *leaves: jnp.stack(leaves), *starts)
    values = jax.vmap(objective)(stacked)
    best = jnp.argmin(jnp.where(jnp.isfinite(values), values, jnp.inf))
    return jax.tree.map(lambda leaf: leaf[best], stacked)


def _initial_variances(config: Config, params: Params) -> jax.Array:
    """diag Σ₀ (D,)."""
    return jnp.concatenate(
        [jnp.full((config.situation_dim,), params.initial_state_var), jnp.full((config.param_dim,), params.initial_var)]
    )


def _initial_omega(x: jax.Array, valid: jax.Array, situation: jax.Array, config: Config, params: Params) -> Omega:
    dtype = x.dtype
    mu0 = prior_mean(situation, config)
    # log N(x | μ₀, Σ₀) up to a constant
    u = -0.5 * jnp.sum((x - mu0[None, :]) ** 2 / _initial_variances(config, params)[None, :], axis=1)
    return Omega(
        u=jnp.where(valid, u, 0.0),
        log_alpha=jnp.log(params.alpha).astype(dtype),
        log_scale=jnp.log(params.scale).astype(dtype),
        log_variance=jnp.full((config.dim,), jnp.log(params.variance), dtype),
        log_c=jnp.zeros((config.outer_iterations,), dtype),
    )


def update(history: History, situation: ArrayLike, config: Config, params: Params) -> tuple[Estimate, Metrics]:
    """One VIP policy estimate for situation s₀ₜ (Algorithm 3): L outer × I inner iterations.

    Args:
      history: the last N ⟨s₀, w, C⟩ (capacity N = ``config.capacity``).
      situation: (d_s,) s₀ₜ in the history's (scaled) coordinates.
      config, params: :class:`Config`, :class:`Params`.

    Returns:
      (:class:`Estimate`, metrics: ``kl`` (final KL of the last outer iteration), ``effective``
      (Σ p_R / max p_R after the n_act loop, last iteration), ``flattening`` (powers applied,
      last iteration), ``rho``, ``alpha``, ``scale`` (k), ``n_valid``, ``nonfinite``).

    Raises:
      ValueError: shapes that do not match ``config``.
    """
    _check_history(history, config)
    x = history.joint.astype(history.params.dtype)
    dtype = x.dtype
    situation = jnp.asarray(situation, dtype)
    if situation.shape != (config.situation_dim,):
        raise ValueError(f"situation has shape {situation.shape}; expected ({config.situation_dim},)")
    params = jax.tree.map(lambda p: jnp.asarray(p, dtype), params)
    valid = history.valid
    costs, nonfinite = contextual.clean_costs(history)
    # the cost model works in units of an exact power of two (1 unless |C| > 2⁵⁰): its
    # covariance squares the costs, which overflowed to inf for costs ~1e36 and left p_R flat;
    # (C − V)/ρ is the same in any units (a fixed temperature is rescaled with them)
    unit = overflow_scale(costs, limit=2.0**50)
    costs = costs / unit
    situations = history.situations.astype(dtype)
    n_outer, d = config.outer_iterations, config.dim
    omega = _initial_omega(x, valid, situation, config, params)
    previous = jnp.zeros((n_outer, d, d), dtype)

    def outer(carry, l_index):
        omega, previous = carry
        available = jnp.arange(n_outer) < l_index  # Σ_1 … Σ_{l−1} (slot j − 1 holds Σ_j)
        n_available = jnp.maximum(jnp.sum(available), 1).astype(dtype)
        omega = dataclasses.replace(omega, log_c=jnp.full((n_outer,), -jnp.log(n_available), dtype))
        _, _, v = q_gaussian(omega, x, valid, situation, previous, available, config, params)
        value, rho = cost_model(situations, costs, v, config, params)
        rho = rho if config.adaptive_temperature else rho / unit
        log_v = jnp.log(jnp.where(valid, v, 1.0))
        log_p = jnp.where(valid & (v > 0), log_v - (costs - value) / rho, -jnp.inf)
        log_p, powers, effective = flatten_to_effective(log_p, valid, params.n_act, config.max_flattening)
        log_target = penalised_target(log_p, valid, params.zero_penalty)

        def objective(o: Omega) -> jax.Array:
            return i_projection_kl(o, x, valid, log_target, situation, previous, available, config, params)

        if config.projection == "M":  # the weighted ML fit of p_R: v = p_R / max p_R
            omega = dataclasses.replace(omega, u=jnp.where(valid & jnp.isfinite(log_p), log_p, -1e30))
            kl = objective(omega)
        else:
            omega, kl = _descend(
                objective,
                _best_start(objective, omega, log_p, x, valid, situation, config.situation_dim),
                config,
                params,
            )
        mu, sigma, _ = q_gaussian(omega, x, valid, situation, previous, available, config, params)
        previous = previous.at[l_index].set(sigma)
        metrics = dict(kl=kl, effective=effective, flattening=powers, rho=rho * unit)
        return (omega, previous), (mu, sigma, metrics)

    (omega, _), (mus, sigmas, per_outer) = lax.scan(outer, (omega, previous), jnp.arange(n_outer))
    mu, sigma = mus[-1], sigmas[-1]
    top = jnp.max(jnp.where(valid, omega.u, -jnp.inf))
    weights = jnp.where(valid, jnp.exp(jnp.where(valid, omega.u - top, 0.0)), 0.0)
    empty = ~jnp.any(valid)
    prior_cov = jnp.diag(_initial_variances(config, params)).astype(dtype)
    mu = jnp.where(empty, prior_mean(situation, config), mu)
    sigma = jnp.where(empty, prior_cov, sigma)
    mean, cov = contextual.conditional(mu, sigma, situation, _COV_JITTER)
    estimate = Estimate(
        joint_mean=mu,
        joint_cov=sigma,
        mean=mean,
        cov=cov,
        chol=jittered_cholesky(cov),
        weights=weights,
        empty=empty,
    )
    metrics = {k: v[-1] for k, v in per_outer.items()}
    metrics.update(
        alpha=jnp.exp(omega.log_alpha),
        scale=jnp.exp(omega.log_scale),
        n_valid=jnp.sum(valid).astype(jnp.int32),
        nonfinite=nonfinite,
    )
    return estimate, metrics


def _check_history(history: History, config: Config) -> None:
    contextual.check_history(history, config.capacity, config.situation_dim, config.param_dim)


def sample(key: Key, estimate: Estimate, n: int) -> jax.Array:
    """n samples w ~ π(w | s₀ₜ) (n, d_w); an empty history's estimate samples U[0, 1]ᵈ instead
    (module docstring (18))."""
    d_w = estimate.mean.shape[0]
    k_normal, k_uniform = jax.random.split(key)
    z = jax.random.normal(k_normal, (n, d_w), estimate.mean.dtype)
    gaussian = estimate.mean[None, :] + z @ estimate.chol.T
    uniform = jax.random.uniform(k_uniform, (n, d_w), estimate.mean.dtype)
    return jnp.where(estimate.empty, uniform, gaussian)


# ---------------------------------------------------------------------------------------------
# The learning loop


def step(
    key: Key,
    history: History,
    situation_fn: Callable[[Key], jax.Array],
    cost_fn: Callable[[Key, jax.Array], jax.Array],
    config: Config,
    params: Params,
    batch: int,
    mesh: Any = None,
) -> tuple[History, Metrics]:
    """One estimate-and-execute step of the learning loop (spec §2.4.5, "outer learning loop").

    Draws s₀ = ``situation_fn(k)``, estimates π(· | s₀) by :func:`update`, samples B = ``batch``
    parameter vectors, clips them into [0, 1], executes them by ``cost_fn(k, w (B, d_w)) -> (B,)``
    (the same key k: one situation for the batch) and appends the triples to the history.

    ``mesh`` (None: one device; ``"auto"``: all local devices; or a 1-D
    :class:`jax.sharding.Mesh`): the sampling is sharded — the B samples are padded to a multiple
    of the device count (copies of the last, dropped after) and placed along the mesh, so that
    ``cost_fn``'s rollouts run B / P per device (:mod:`mpjax.sharding`); the update itself, over
    the whole history, runs replicated. ``cost_fn`` must then be row-wise (sample i's cost depends
    on w[i] and the key only, as a batch of episodes is). Given the same estimate, samples and
    costs equal the one-device ones to float32 rounding (rtol 10⁻⁵ with the M-projection,
    measured on 4 forced host devices). The replicated update is, however, another compiled
    program, and the I-projection's grid line searches (L × I steps) can amplify its rounding:
    on the 2-link balancer (N = 128) the estimates differed (KL 0.0528 vs 0.0557), so did the
    samples (by 0.02) and, the costs being discontinuous in the fall time, the costs.

    Returns:
      (history, metrics of :func:`update` plus ``cost_mean``, ``cost_min`` of the batch).
    """
    check_int("batch", batch, 1)
    mesh = sharding.resolve_mesh(mesh)
    if mesh is not None:
        # the update is replicated: pinned so, or the partitioner carries the samples' row sharding
        # back through the history's append into the update's N axis (its n_act while_loop then
        # hung on 4 forced host devices, balance-2link, I-projection)
        history = sharding.place_replicated(history, mesh)
    k_situation, k_sample = jax.random.split(key)
    situation = situation_fn(k_situation)
    estimate, metrics = update(history, situation, config, params)
    w = jnp.clip(sample(k_sample, estimate, batch), 0.0, 1.0)
    costs = _sharded_costs(cost_fn, k_situation, w, mesh)
    if mesh is not None:
        w, costs = sharding.place_replicated((w, costs), mesh)
    history = contextual.append(history, situation, w, costs)
    finite = jnp.where(jnp.isfinite(costs), costs, jnp.nan)
    return history, {**metrics, "cost_mean": jnp.nanmean(finite), "cost_min": jnp.nanmin(finite)}


def _sharded_costs(cost_fn: Callable[[Key, jax.Array], jax.Array], key: Key, w: jax.Array, mesh) -> jax.Array:
    """``cost_fn(key, w)`` with the B rows of w sharded over ``mesh`` (None: as is)."""
    if mesh is None:
        return cost_fn(key, w)
    n = w.shape[0]
    pad = sharding.padding(n, mesh)
    costs = cost_fn(sharding.place_replicated(key, mesh), sharding.place_rows(sharding.pad_rows(w, pad), mesh))
    return sharding.drop_rows(sharding.place_rows(costs, mesh), n, pad)


def empty_history(config: Config, dtype: jax.typing.DTypeLike = jnp.float32) -> History:
    """An empty history of ``config.capacity`` slots."""
    return contextual.empty(config.capacity, config.situation_dim, config.param_dim, dtype)
