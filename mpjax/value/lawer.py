"""LAWER: fitted Q-iteration by locally advantage-weighted regression (thesis Ch. 4, Algorithm 1).

Notation (N transitions ⟨s_i, a_i, r_i, s'_i, d_i⟩ in a buffer of capacity N; ds, da sizes;
k = 0 … L−1 the FQI iteration):

  w_i(s)   = exp(−(s_i − s)ᵀ D (s_i − s)),   w_ij = w_i(s_j)         state kernel (no ½ factor)
  w^a_ij   = exp(−(a_i − a_j)ᵀ D_A (a_i − a_j))                      action kernel
  φ_i      = γ^{d_i}                                                  discount (γ for MDP steps)
  Q̃_{k+1}(i) = r_i + φ_i V_k(s'_i)                                    targets (thesis Eq. 4.1)
  Q_{k+1}(s_i, a_i)  local linear fit in [1, s, a] with W = diag(w_j(s_i) w^a_j(a_i))  (Eq. 4.15)
  A(i)     = Q_{k+1}(s_i, a_i) − V_k(s_i)                             advantage (old V_k, Algorithm 1)
  m_A(s_i) = Σ_j w_ij A(j) / Σ_j w_ij                                  (Eq. 4.14)
  σ²_A(s_i)= Σ_j w_ij (A(j) − m_A(s_j))² / Σ_j w_ij                    (Eq. 4.14 as printed, "literal")
           = Σ_j w_ij (A(j) − m_A(s_i))² / Σ_j w_ij                    (``variance_form="local_mean"``)
  Ā(i)     = (A(i) − m_A(s_i)) / σ_A(s_i),   u_i = exp(τ Ā(i))        (Eq. 4.13, Algorithm 1)
  V_{k+1}(s) = local linear fit in [1, s] of the targets Q̃_{k+1} with U = diag(w_j(s) u_j)  (Eq. 4.16)
  V_{k+1}(s) ← min(V_{k+1}(s), max_{j: w_j(s) > 0.001} Q̃_{k+1}(j))   upper bound (§4.4.1)
  V_{k+1}(s) ← max(V_{k+1}(s), min_{j: w_j(s) > 0.001} Q̃_{k+1}(j))   optional lower bound (below)
  π(a|s)   = N(a | μ(s), diag σ²(s)),  μ(s) = local linear fit of the actions with U   (Eq. 4.17)
  σ²(s)    = (σ²_init α₀ + Σ_j w_j(s) u_j (a_j − μ(s_j))²) / (α₀ + Σ_j w_j(s) u_j)     (Eq. 4.17)

Every local fit is ridge regression (the Ch. 4 footnote): β = (Zᵀ W Z + Λ)⁻¹ Zᵀ W y with
z_j = [1, x̃_j − x̃_q] expanded at the query q, x̃ = √D s (resp. √diag(D, D_A) [s, a]) the
coordinates in kernel-bandwidth units; the prediction is β₀. Λ = λ (Σ_j W_j) diag(0, 1, …, 1)
(``Config.ridge_form="relative"``, the default) or λI (``"absolute"``); see **Chosen**.

Structure exploited (one FQI run = one data set, L iterations): the kernels and the Q design
do not change across iterations, so :func:`prepare` builds them once — the data in bandwidth
units and the discounts (shared), then one kernel storage — and each iteration
(:func:`iteration`) is a few products of that storage's operators: Q = H Q̃ at the data,
state-kernel products for m_A and σ²_A, and the moments of the V fit at the 2N queries
{s_i} ∪ {s'_i}. The storages and their operators are in :mod:`mpjax.value.lawer_kernels`;
``Config.kernel`` picks one:

* ``"dense"`` — the N × N state kernels at {s_i} and {s'_i} and H, stored (3N² floats; 2.7 GB
  at N = 15000 in float32).
* ``"chunked"`` — nothing of size N²: every kernel product recomputes its kernel in blocks of
  ``query_chunk`` queries. Memory O(query_chunk · N); for N beyond the dense limit (50000 on a GPU).
* ``"neighbours"`` — the kernels truncated to the ``n_neighbours`` nearest samples (state
  distance) of each query, found once per run; storage O(N K (ds + 1)(ds + 2)/2), iterations
  O(N K). An approximation: ``Result.truncated_weight`` reports the largest state-kernel weight
  left out (the (K+1)-th neighbour's, over all queries); watch it (≲ 1e-3 is harmless, the
  bound's own threshold). Exact when K ≥ N. :func:`policy` always uses the full kernel.
* ``"auto"`` — ``"dense"`` for N ≤ ``dense_max``, else ``"chunked"``.

All three compute the same quantities; dense and chunked agree to rounding.

**Chosen** where the texts are silent (spec part 1 §5):

* τ default 4 (thesis §7.5: "τ was set to 4" for flat LAWER; Ch. 4 gives no value);
  σ_init default = half the action range ((high − low)/2) — "the bandwidth of the action
  space"; ridge λ default 1e-6 on every local fit (Q, V and policy).
* Ridge form (the footnote's σI; the thesis gives neither σ nor the coordinates it acts in):
  **relative** — λ times the fit's summed weights Σ_j W_j, on the slopes only (measured per
  kernel bandwidth), the offset β₀ (= the prediction, the design being expanded at the query)
  unpenalised. Reason: u_i = exp(τĀ_i) is unnormalised and spans many decades (e^±20 on the
  pendulum), so an absolute λI is negligible where one sample's u dominates a neighbourhood
  (effective sample size ≈ 1: the slopes are then set by rounding and by samples 10⁶ times
  lighter, and the fit extrapolates to the query), and it pulls β₀ toward 0 — the most
  optimistic value for rewards ≤ 0 — where Σ_j w_j u_j is small. The relative form is
  invariant to the scale of u (as the weighted least-squares solution itself), shrinks the
  slopes to 0 (a local weighted mean) when the weighted samples do not determine them, and
  adds no bias to the level of V. ``ridge_form="absolute"`` keeps λI (offset included).
  A neighbourhood with no weight at all (Σ_j W_j = 0) predicts β = 0 (no 0/0); for V the
  bounds then apply.
* The upper bound uses the targets Q̃_{k+1}(j) (the vector 𝐐_{k+1} of Eq. 4.15); if no sample
  has w_j(s) > ``bound_threshold``, the target of the nearest sample bounds.
* **Lower bound** (``Config.lower_bound``, an option, default off as in the thesis, which bounds
  V from above only):
  V_{k+1}(s) ≥ min_{j: w_j(s) > 0.001} Q̃_{k+1}(j) (nearest sample's target if none), so V stays
  within the range of the targets near s and FQI cannot diverge. Reason (measured, pendulum
  swing-up c₂ = 0.005, 6000 samples, τ = 4, λ = 1e-3, neighbour kernels): with the upper
  bound alone, a V error at one sample raises its advantage to Ā ≈ 6 (u ≈ e²⁴), that sample
  then dominates the V fits around it, the local linear model extrapolates to the successor
  states, V(s') falls below every target, and the error grows each iteration — mean V −75
  after 30 iterations, −4·10¹⁸ after 150 (the same in float64; a downward divergence, which
  the upper bound cannot catch), and the greedy policy stops swinging up (return −1187 vs −244
  after 20 iterations). With the relative ridge alone this data set no longer diverges (V ∈
  [−994, −2.9] after 150 iterations, return −252), but sparse random data sets still do
  (``tests/value/test_lawer.py``); with both, V ∈ [−243, −2.9], return −251. Full pendulum
  runs (6 cycles, L = 150, c₂ = 0.005, final greedy return) were better without the lower bound
  (seeds 0 / 1: −206 / −299 relative ridge alone, −378 / −404 with the lower bound), so it is
  off by default; switch it on where V diverges (watch ``Result.metrics["v_mean"]``).
* σ_A is floored at 1e-6 (1 + mean_j |A(j)|) (no 0/0 where all neighbours have equal
  advantages); the exponent τĀ is capped at 50 (u ≤ e⁵⁰, no float32 overflow) and the number
  of capped weights is reported. u is not normalised (the α₀ prior of Eq. 4.17 depends on its scale).
* A non-finite V estimate is treated as worst: replaced by the smallest valid target, and counted.
* Moments are accumulated about the data mean and shifted exactly to each query; the shift's
  rounding is covered by a jitter 10 ε Σ_j w_j (1 + |x̃_q|²) on the slope diagonal (ε the
  machine epsilon; 1e-4 of the slope scale at 30 bandwidths from the mean in float32), which
  keeps an isolated sample's design positive definite. The neighbours mode uses exact pair
  differences instead (no jitter); :func:`policy` too.
* The nearest sample (fallback of the upper bound) is the one of smallest D-distance.
* V_0 = 0 at every FQI run (Algorithm 1); the policy uses the last iteration's u.
* The policy mean is clipped to the action box; the variance uses μ(s_j) at the data points,
  computed once at the end of :func:`fit` (``Result.action_mean``).
* Local forgetting (:func:`forget`; the texts give no rule): the kernel density
  ρ_i = Σ_j w_ij of every sample is computed; samples with ρ_i above a threshold (default: the
  median density) are "oversampled"; to bring the data set down to ``max_samples`` the oldest
  oversampled samples go first, then (only if needed) the oldest of the rest.

References: G. Neumann, PhD thesis (TU Graz 2012), Ch. 4 (Algorithm 1, Eqs. 4.13–4.17 and the
ridge footnote) and §7.3; G. Neumann, J. Peters, "Fitted Q-iteration by advantage weighted
regression", NIPS 2009; C. G. Atkeson, A. W. Moore, S. Schaal, "Locally weighted learning",
AI Review 11 (1997).
"""

from __future__ import annotations

from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jax.typing import ArrayLike, DTypeLike

from mpjax._checks import (
    check_bool,
    check_choice,
    check_int,
    check_interval,
    check_nonnegative,
    check_positive,
    concrete,
)
from mpjax._linalg import map_chunks, spd_solve_batched
from mpjax._struct import config_dataclass, pytree_dataclass
from mpjax.value import fqi
from mpjax.value.fqi import Transitions
from mpjax.value.lawer_kernels import (
    HIGHEST,
    STORAGES,
    KernelStorage,
    Samples,
    add_ridge,
    moment_columns,
    solve_moments,
    unit_sq_dist,
)

__all__ = [
    "Cache",
    "Config",
    "Params",
    "Result",
    "check_params",
    "default_params",
    "density",
    "fit",
    "forget",
    "iteration",
    "policy",
    "prepare",
]

KERNELS = ("auto", "dense", "chunked", "neighbours")
VARIANCE_FORMS = ("literal", "local_mean")
RIDGE_FORMS = ("relative", "absolute")
EXPONENT_MAX = 50.0  # cap on τĀ: u ≤ e⁵⁰ stays far from float32 overflow in the moment sums


@config_dataclass
class Config:
    """Static switches and sizes of LAWER.

    Attributes:
      n_iterations: L, FQI iterations per run (pendulum 150, acrobot 100, puddle worlds 50).
      variance_form: ``"literal"`` (Eq. 4.14 as printed, m_A(s_j)) or ``"local_mean"`` (m_A(s_i)).
      bound_threshold: kernel weight above which a sample's target bounds V (thesis: 0.001).
      kernel: ``"auto"``, ``"dense"``, ``"chunked"`` or ``"neighbours"`` (module docstring).
      dense_max: largest N for which ``"auto"`` picks ``"dense"``.
      query_chunk: queries per block in the chunked computations.
      n_neighbours: K, neighbours per query for ``kernel="neighbours"``.
      ridge_form: ``"relative"`` (λ Σ_j W_j on the slopes only; default) or ``"absolute"`` (λI,
        offset included) — module docstring.
      lower_bound: also bound V from below by the smallest target near the query (default False:
        the thesis' upper bound alone) — module docstring.
    """

    n_iterations: int = 150
    variance_form: str = "literal"
    bound_threshold: float = 1e-3
    kernel: str = "auto"
    dense_max: int = 16384
    query_chunk: int = 512
    n_neighbours: int = 256
    ridge_form: str = "relative"
    lower_bound: bool = False

    def __post_init__(self) -> None:
        for name in ("n_iterations", "dense_max", "query_chunk", "n_neighbours"):
            check_int(f"lawer.Config.{name}", getattr(self, name), 1)
        check_choice("lawer.Config.variance_form", self.variance_form, VARIANCE_FORMS)
        check_choice("lawer.Config.ridge_form", self.ridge_form, RIDGE_FORMS)
        check_bool("lawer.Config.lower_bound", self.lower_bound)
        check_choice("lawer.Config.kernel", self.kernel, KERNELS)
        t = self.bound_threshold
        if isinstance(t, bool) or not isinstance(t, int | float) or not (0.0 < t < 1.0):
            raise ValueError(f"lawer.Config.bound_threshold={t!r} must be a number in (0, 1)")

    def mode(self, n: int) -> str:
        """The kernel storage used for a data set of capacity n (resolves ``"auto"``)."""
        if self.kernel != "auto":
            return self.kernel
        return "dense" if n <= self.dense_max else "chunked"


@pytree_dataclass
class Params:
    """What one may sweep or vmap (all float arrays).

    Attributes:
      state_metric: (ds,) diagonal of D (inverse squared bandwidths; pendulum (30, 3)).
      action_metric: (da,) diagonal of D_A (pendulum (2,)).
      tau: () greediness τ > 0 of u = exp(τĀ).
      gamma: () discount γ ∈ (0, 1] per unit of duration (0.99 in all Ch. 4 experiments).
      ridge: () ridge λ ≥ 0 of every local fit.
      alpha0: () prior weight α₀ ≥ 0 of σ²_init in Eq. 4.17 (thesis: 3).
      sigma_init: (da,) σ_init > 0, the prior exploration standard deviation.
      action_low: (da,) lower action bounds.
      action_high: (da,) upper action bounds.
    """

    state_metric: jax.Array
    action_metric: jax.Array
    tau: jax.Array
    gamma: jax.Array
    ridge: jax.Array
    alpha0: jax.Array
    sigma_init: jax.Array
    action_low: jax.Array
    action_high: jax.Array


@pytree_dataclass
class Cache:
    """What one FQI run precomputes once per data set (:func:`prepare`); shapes for N samples.

    Attributes:
      factors: (N,) discounts φ_i = γ^{d_i}.
      kernels: the kernel storage ``config.mode(N)`` picked (:mod:`mpjax.value.lawer_kernels`):
        a :class:`~mpjax.value.lawer_kernels.DenseKernels`, ``ChunkedKernels`` or
        ``NeighbourKernels``, each holding the data in bandwidth units (``kernels.samples``), its
        own kernels, the row sums, nearest samples and ``truncated_weight``.
    """

    factors: jax.Array
    kernels: KernelStorage


@pytree_dataclass
class Result:
    """The outcome of one LAWER FQI run (:func:`fit`); shapes for N samples.

    Attributes:
      v_s: (N,) V_L(s_i).
      v_next: (N,) V_L(s'_i).
      q_targets: (N,) the last targets Q̃_L(i).
      q_fit: (N,) Q_L(s_i, a_i).
      u: (N,) the last advantage weights u_i (0 in invalid rows).
      action_mean: (N, da) the policy mean μ(s_j) at the data states (unclipped).
      truncated_weight: () the largest state-kernel weight the neighbour lists leave out (0 for the
        exact storages; module docstring).
      metrics: dict of (L,) arrays per iteration: ``delta_v`` (mean |V_{k+1}(s_i) − V_k(s_i)|),
        ``max_delta_v``, ``v_mean``, ``n_nonfinite`` (V estimates replaced as worst),
        ``n_bounded`` (V estimates lowered by the upper bound), ``n_lower_bounded`` (raised by the
        lower bound, 0 unless ``Config.lower_bound``), ``n_exp_capped`` (τĀ capped), ``n_dropped``
        (rows with a NaN/inf entry left out of the fit: :func:`mpjax.value.fqi.drop_nonfinite`).
    """

    v_s: jax.Array
    v_next: jax.Array
    q_targets: jax.Array
    q_fit: jax.Array
    u: jax.Array
    action_mean: jax.Array
    truncated_weight: jax.Array
    metrics: dict


# ---------------------------------------------------------------------------------------------
# Parameters and validation


def default_params(
    config: Config,
    state_metric: ArrayLike,
    action_metric: ArrayLike,
    action_low: ArrayLike,
    action_high: ArrayLike,
    *,
    tau: float = 4.0,
    gamma: float = 0.99,
    ridge: float = 1e-6,
    alpha0: float = 3.0,
    sigma_init: ArrayLike | None = None,
    dtype: DTypeLike | None = None,
) -> Params:
    """Validated :class:`Params` with the thesis' constants (α₀ = 3, γ = 0.99) and the module's choices.

    Args:
      config: the configuration (unused except for validation symmetry).
      state_metric: (ds,) diagonal of D.
      action_metric: (da,) diagonal of D_A.
      action_low, action_high: (da,) action box (scalars are broadcast).
      tau, gamma, ridge, alpha0: scalars (see :class:`Params`).
      sigma_init: (da,) or scalar σ_init; default (high − low) / 2.
      dtype: float dtype of all fields; default: JAX's default float, float64 under
        ``jax_enable_x64`` (resolved at call time).

    Raises:
      ValueError: see :func:`check_params`.
    """
    del config
    dtype = jnp.result_type(float) if dtype is None else dtype
    sm = jnp.asarray(state_metric, dtype)
    am = jnp.asarray(action_metric, dtype)
    if sm.ndim != 1 or am.ndim != 1:
        raise ValueError(
            f"state_metric {tuple(sm.shape)} and action_metric {tuple(am.shape)} must be 1-D diagonals (ds,), (da,)"
        )
    da = am.shape[0]
    low = jnp.broadcast_to(jnp.asarray(action_low, dtype), (da,))
    high = jnp.broadcast_to(jnp.asarray(action_high, dtype), (da,))
    sig = 0.5 * (high - low) if sigma_init is None else jnp.broadcast_to(jnp.asarray(sigma_init, dtype), (da,))
    params = Params(
        state_metric=sm,
        action_metric=am,
        tau=jnp.asarray(tau, dtype),
        gamma=jnp.asarray(gamma, dtype),
        ridge=jnp.asarray(ridge, dtype),
        alpha0=jnp.asarray(alpha0, dtype),
        sigma_init=sig,
        action_low=low,
        action_high=high,
    )
    check_params(params, sm.shape[0], da)
    return params


def check_params(params: Params, ds: int, da: int) -> None:
    """Raise ``ValueError`` for fields of the wrong shape or (when concrete) out of range.

    τ > 0, γ ∈ (0, 1], λ ≥ 0, α₀ ≥ 0, metrics > 0, σ_init > 0, low < high, all finite.
    """
    shapes = {
        "state_metric": (ds,),
        "action_metric": (da,),
        "sigma_init": (da,),
        "action_low": (da,),
        "action_high": (da,),
        "tau": (),
        "gamma": (),
        "ridge": (),
        "alpha0": (),
    }
    for name, shape in shapes.items():
        got = tuple(np.shape(getattr(params, name)))
        if got != shape:
            raise ValueError(f"lawer.Params.{name} has shape {got}; expected {shape} (ds={ds}, da={da})")
    for name in ("state_metric", "action_metric", "sigma_init", "tau"):
        check_positive(f"lawer.Params.{name}", getattr(params, name))
    check_interval("lawer.Params.gamma", params.gamma, 0.0, 1.0)
    for name in ("ridge", "alpha0"):
        check_nonnegative(f"lawer.Params.{name}", getattr(params, name))
    low, high = concrete(params.action_low), concrete(params.action_high)
    if low is not None and high is not None and not (np.all(np.isfinite(low + high)) and np.all(low < high)):
        raise ValueError(f"lawer.Params.action_low={low!r} must be finite and < action_high={high!r}")


def _check_data(params: Params, transitions: Transitions) -> None:
    if not isinstance(transitions, Transitions):
        raise ValueError(f"transitions is a {type(transitions).__name__}; expected fqi.Transitions")
    ds, da = transitions.s.shape[1], transitions.a.shape[1]
    check_params(params, ds, da)


# ---------------------------------------------------------------------------------------------
# Precomputation: the shared part (bandwidth units, discounts), then one kernel storage


def _samples(params: Params, t: Transitions) -> Samples:
    """The data in kernel-bandwidth units about the mean of the valid samples (module notation)."""
    dtype = t.r.dtype
    valid = t.valid
    count = jnp.maximum(jnp.sum(valid.astype(dtype)), 1.0)
    s = jnp.where(valid[:, None], t.s, 0.0)
    sn = jnp.where(valid[:, None], t.s_next, 0.0)
    a = jnp.where(valid[:, None], t.a, 0.0)
    s_mean = jnp.sum(s, axis=0) / count
    a_mean = jnp.sum(a, axis=0) / count
    sq_s, sq_a = jnp.sqrt(params.state_metric.astype(dtype)), jnp.sqrt(params.action_metric.astype(dtype))
    xs = (s - s_mean[None, :]) * sq_s[None, :]
    xn = jnp.where(valid[:, None], (sn - s_mean[None, :]) * sq_s[None, :], 0.0)
    xa = (a - a_mean[None, :]) * sq_a[None, :]
    return Samples(valid=valid, xs=xs, xn=xn, xq=jnp.concatenate([xs, xa], axis=1))


@partial(jax.jit, static_argnums=0)
def prepare(config: Config, params: Params, transitions: Transitions) -> Cache:
    """Everything of one FQI run that does not change across its L iterations.

    The data in bandwidth units, the discounts φ_i = γ^{d_i} and the kernel storage picked by
    ``config.mode(N)`` (:mod:`mpjax.value.lawer_kernels`: kernels or neighbour lists at the
    queries {s_i} and {s'_i}, the Q map H or its rows g_i, row sums, nearest samples).

    Args:
      config: static configuration (``config.mode(N)`` picks the storage).
      params: metrics D, D_A, γ, λ.
      transitions: N transitions (a fixed-capacity buffer; invalid rows are ignored).

    Returns:
      The :class:`Cache`.
    """
    t = transitions
    samples = _samples(params, t)
    storage = STORAGES[config.mode(t.r.shape[0])]
    return Cache(
        factors=fqi.discount_factors(t, gamma=params.gamma.astype(t.r.dtype)),
        kernels=storage.build(config, samples, params.ridge.astype(t.r.dtype)),
    )


# ---------------------------------------------------------------------------------------------
# One FQI iteration and the full run


def _iteration(
    config: Config, params: Params, t: Transitions, v_s: jax.Array, v_next: jax.Array, cache: Cache
) -> tuple[jax.Array, jax.Array, jax.Array, dict]:
    kern = cache.kernels  # the storage's operators (lawer_kernels); this code never asks which one
    valid = kern.samples.valid
    dtype = t.r.dtype
    vmask = valid.astype(dtype)
    count = jnp.maximum(jnp.sum(vmask), 1.0)
    y = fqi.targets(t, v_next, cache.factors)  # Algorithm 1: Q̃_{k+1}(i) = r_i + γ V_k(s'_i)
    ty = kern.targets(y)  # Q̃ as the storage reads it (neighbour lists: gathered once per iteration)
    q = kern.q_map(config, ty)  # Eq. 4.15 at (s_i, a_i)
    adv = jnp.where(valid, q - v_s, 0.0)  # Algorithm 1: A(i) = Q_{k+1}(s_i, a_i) − V_k(s_i)
    rs = jnp.maximum(kern.row_sum, jnp.finfo(dtype).tiny)
    if config.variance_form == "literal":
        m = kern.smooth(config, adv[:, None])[:, 0] / rs  # thesis Eq. 4.14, m_A(s_i)
        dev = jnp.where(valid, jnp.square(adv - m), 0.0)
        var = kern.smooth(config, dev[:, None])[:, 0] / rs  # Eq. 4.14 as printed: A(j) − m_A(s_j)
    else:
        centre = jnp.sum(adv) / count  # global shift: less cancellation in E[A²] − E[A]²
        ac = jnp.where(valid, adv - centre, 0.0)
        mom = kern.smooth(config, jnp.stack([ac, ac * ac], axis=1)) / rs[:, None]
        m = mom[:, 0] + centre
        var = mom[:, 1] - jnp.square(mom[:, 0])  # Σ_j w_ij (A(j) − m_A(s_i))² / Σ_j w_ij
    floor = 1e-6 * (1.0 + jnp.sum(jnp.abs(adv)) / count)
    sd = jnp.maximum(jnp.sqrt(jnp.maximum(var, 0.0)), floor)
    expo = params.tau.astype(dtype) * (adv - m) / sd  # τĀ(s_i, a_i), thesis Eq. 4.13
    capped = valid & (expo > EXPONENT_MAX)
    u = jnp.exp(jnp.minimum(expo, EXPONENT_MAX))
    u = jnp.where(valid & jnp.isfinite(u), u, 0.0)  # Algorithm 1: u_i = exp(τ(A(i) − m_A(s_i))/σ_A(s_i))
    ridge = params.ridge.astype(dtype)
    y_worst = jnp.min(jnp.where(valid, y, jnp.inf))
    y_worst = jnp.where(jnp.isfinite(y_worst), y_worst, 0.0)
    fit_s, fit_n = kern.v_fits(config, ty, u, ridge)  # Eq. 4.16 at {s_i} and {s'_i}

    def value_at(which, fit):
        bound = kern.near_max(config, which, ty)  # §4.4.1: max_{j: w_j(s) > 0.001} Q̃_{k+1}(j)
        nearest = y[kern.nearest_s if which == "s" else kern.nearest_n]  # no sample near: its target bounds
        bound = jnp.where(bound > -jnp.inf, bound, nearest)
        bad = ~jnp.isfinite(fit)
        fit = jnp.where(bad, y_worst, fit)
        lowered = jnp.zeros_like(valid)
        if config.lower_bound:  # module docstring (**Chosen**): min_{j: w_j(s) > 0.001} Q̃_{k+1}(j) ≤ V
            low = kern.near_min(config, which, ty)
            low = jnp.where(low < jnp.inf, low, nearest)
            lowered = fit < low
            fit = jnp.maximum(fit, low)
        bounded = fit > bound
        return jnp.where(valid, jnp.minimum(fit, bound), 0.0), bad & valid, bounded & valid, lowered & valid

    v_s_new, bad_s, bnd_s, low_s = value_at("s", fit_s)
    v_n_new, bad_n, bnd_n, low_n = value_at("n", fit_n)
    delta = jnp.where(valid, jnp.abs(v_s_new - v_s), 0.0)
    i32 = jnp.int32
    metrics = {
        "delta_v": jnp.sum(delta) / count,
        "max_delta_v": jnp.max(delta),
        "v_mean": jnp.sum(v_s_new) / count,
        "n_nonfinite": jnp.sum(bad_s.astype(i32)) + jnp.sum(bad_n.astype(i32)),
        "n_bounded": jnp.sum(bnd_s.astype(i32)) + jnp.sum(bnd_n.astype(i32)),
        "n_lower_bounded": jnp.sum(low_s.astype(i32)) + jnp.sum(low_n.astype(i32)),
        "n_exp_capped": jnp.sum(capped.astype(i32)),
    }
    return v_s_new, v_n_new, u, {"q_targets": y, "q_fit": jnp.where(valid, q, 0.0), "metrics": metrics}


@partial(jax.jit, static_argnums=0)
def _iteration_jit(config, params, t, v_s, v_next, cache):
    return _iteration(config, params, t, v_s, v_next, cache)


def iteration(
    config: Config, params: Params, transitions: Transitions, v_s: ArrayLike, v_next: ArrayLike, cache: Cache
) -> tuple[jax.Array, jax.Array, jax.Array, dict[str, Any]]:
    """One FQI iteration of Algorithm 1 over all N samples (one jitted call).

    Args:
      config: static configuration.
      params: τ, γ, λ, metrics.
      transitions: the N transitions of :func:`prepare`.
      v_s: (N,) V_k(s_i).
      v_next: (N,) V_k(s'_i).
      cache: :func:`prepare` (config, params, transitions).

    Returns:
      (v_s (N,) V_{k+1}(s_i), v_next (N,) V_{k+1}(s'_i), u (N,) advantage weights, aux) with aux
      = {"q_targets": (N,) Q̃_{k+1}, "q_fit": (N,) Q_{k+1}(s_i, a_i), "metrics": dict of () arrays
      (the keys of :class:`Result`'s metrics)}.
    """
    n = transitions.r.shape[0]
    if np.shape(v_s) != (n,) or np.shape(v_next) != (n,):
        raise ValueError(f"v_s {np.shape(v_s)} and v_next {np.shape(v_next)} must have shape ({n},)")
    return _iteration_jit(config, params, transitions, v_s, v_next, cache)


@partial(jax.jit, static_argnums=0)
def _fit(config: Config, params: Params, t: Transitions) -> Result:
    t, n_dropped = fqi.drop_nonfinite(t)  # rows with a NaN/inf entry are left out (counted)
    cache = prepare(config, params, t)
    n = t.r.shape[0]
    zeros = jnp.zeros((n,), t.r.dtype)

    def step(carry, _):
        v_s, v_n, _, _, _ = carry
        v_s, v_n, u, aux = _iteration(config, params, t, v_s, v_n, cache)
        return (v_s, v_n, u, aux["q_targets"], aux["q_fit"]), aux["metrics"]

    (v_s, v_n, u, y, q), metrics = lax.scan(step, (zeros, zeros, zeros, zeros, zeros), None, length=config.n_iterations)
    metrics = {**metrics, "n_dropped": jnp.full((config.n_iterations,), n_dropped, jnp.int32)}
    # Policy mean at the data states (for the variance of Eq. 4.17), same kernel as V.
    a = jnp.where(t.valid[:, None], t.a, 0.0)
    xs = cache.kernels.samples.xs
    mom = cache.kernels.smooth(config, moment_columns(xs, a, u))
    mu, _ = solve_moments(mom, xs, a.shape[1], params.ridge.astype(t.r.dtype), config.ridge_form)  # Eq. 4.17
    mu = jnp.where(t.valid[:, None], mu, 0.0)
    return Result(
        v_s=v_s,
        v_next=v_n,
        q_targets=y,
        q_fit=q,
        u=u,
        action_mean=mu,
        truncated_weight=cache.kernels.truncated_weight,
        metrics=metrics,
    )


def fit(config: Config, params: Params, transitions: Transitions) -> Result:
    """One LAWER FQI run (Algorithm 1 from V_0 = 0, L iterations in ``lax.scan``): one jitted call.

    Compiles once per (config, capacity, dtype); data sets of the same capacity reuse it.

    Args:
      config: static configuration (``n_iterations`` = L).
      params: :class:`Params`.
      transitions: N transitions (fixed-capacity buffer, ``valid`` marks the used rows).

    Returns:
      :class:`Result`.

    Raises:
      ValueError: params that do not fit the transitions or are out of range (τ ≤ 0, …).
    """
    _check_data(params, transitions)
    return _fit(config, params, transitions)


# ---------------------------------------------------------------------------------------------
# Policy and local forgetting


def policy(
    config: Config, params: Params, transitions: Transitions, result: Result, s: ArrayLike
) -> tuple[jax.Array, jax.Array]:
    """The Gaussian policy of thesis Eq. 4.17 at one state: mean (clipped to the box) and std.

    μ(s) is the local linear fit of the actions with weights w_j(s) u_j (ridge λ);
    σ²(s) = (σ²_init α₀ + Σ_j w_j(s) u_j (a_j − μ(s_j))²) / (α₀ + Σ_j w_j(s) u_j) per action
    dimension, with u and μ(s_j) from ``result``. Greedy evaluation uses the mean. Traceable
    (use inside ``jit``; ``jax.vmap`` over s for many states); cost O(N (ds + da)²).

    Args:
      config: static configuration (unused; for a uniform signature).
      params: :class:`Params` (D, λ, α₀, σ_init, action box).
      transitions: the N transitions ``result`` was fitted on.
      result: :func:`fit` output.
      s: (ds,) state.

    Returns:
      (mean (da,), std (da,)).

    Raises:
      ValueError: s not of shape (ds,).
    """
    t = transitions
    ds = t.s.shape[1]
    if np.shape(s) != (ds,):
        raise ValueError(f"s has shape {np.shape(s)}; expected ({ds},)")
    dtype = t.r.dtype
    sq = jnp.sqrt(params.state_metric.astype(dtype))
    d = jnp.where(t.valid[:, None], (t.s - jnp.asarray(s, dtype)[None, :]) * sq[None, :], 0.0)  # (N, ds)
    w = jnp.where(t.valid, jnp.exp(-jnp.sum(d * d, axis=1)), 0.0)
    wu = w * result.u  # U = diag(w_i(s) u_i)
    z = jnp.concatenate([jnp.ones((d.shape[0], 1), dtype), d], axis=1)  # (N, 1 + ds)
    a_mat = jnp.einsum("n,na,nb->ab", wu, z, z, precision=HIGHEST)
    a_mat = add_ridge(a_mat, params.ridge.astype(dtype), config.ridge_form)
    acts = jnp.where(t.valid[:, None], t.a, 0.0)
    b = jnp.einsum("n,na,nk->ak", wu, z, acts, precision=HIGHEST)
    mean = spd_solve_batched(a_mat, b)[0]  # thesis Eq. 4.17, μ(s) = s̃ᵀ(SᵀUS + λI)⁻¹SᵀU𝐀
    total = jnp.sum(wu)
    resid = jnp.sum(wu[:, None] * jnp.square(acts - result.action_mean), axis=0)
    alpha0 = params.alpha0.astype(dtype)
    var = (jnp.square(params.sigma_init.astype(dtype)) * alpha0 + resid) / (alpha0 + total)  # Eq. 4.17
    mean = jnp.where(jnp.isfinite(mean), mean, 0.5 * (params.action_low + params.action_high))
    mean = jnp.clip(mean, params.action_low, params.action_high)
    std = jnp.sqrt(jnp.where(jnp.isfinite(var), var, jnp.square(params.sigma_init)))
    return mean.astype(dtype), std.astype(dtype)


def density(config: Config, params: Params, transitions: Transitions) -> jax.Array:
    """Kernel density ρ_i = Σ_j w_ij of every sample over the valid samples (0 in invalid rows): (N,).

    Chunked over query blocks (memory O(query_chunk · N)).
    """
    return _density(config, params, transitions)


@partial(jax.jit, static_argnums=0)
def _density(config, params, t):
    sq = jnp.sqrt(params.state_metric.astype(t.s.dtype))
    x = jnp.where(t.valid[:, None], t.s, 0.0) * sq[None, :]
    vmask = t.valid.astype(t.s.dtype)

    def block(q):
        return jnp.matmul(jnp.exp(-unit_sq_dist(q, x)), vmask, precision=HIGHEST)

    return jnp.where(t.valid, map_chunks(block, x, config.query_chunk), 0.0)


def forget(
    config: Config,
    params: Params,
    transitions: Transitions,
    max_samples: ArrayLike,
    density_threshold: ArrayLike | None = None,
) -> Transitions:
    """Local forgetting: drop the oldest samples of oversampled regions down to ``max_samples``.

    A valid sample is oversampled when its kernel density ρ_i = Σ_j w_ij (:func:`density`)
    exceeds ``density_threshold`` (default: the median density of the valid samples). If more
    than ``max_samples`` samples are valid, the excess is removed, oldest oversampled samples
    first, then (only if these do not suffice) the oldest other samples. Densities are computed
    once, before any removal. Jittable (fixed shapes); removed rows become invalid (stamp −1).

    Args:
      config: static configuration (``query_chunk``).
      params: :class:`Params` (uses D).
      transitions: the buffer.
      max_samples: () int, the largest number of samples to keep.
      density_threshold: optional () float ρ threshold.

    Returns:
      The transitions with the forgotten rows marked invalid.

    Raises:
      ValueError: a concrete max_samples < 0.
    """
    ms = concrete(max_samples)
    if ms is not None and (ms.shape != () or ms < 0):
        raise ValueError(f"max_samples={max_samples!r} must be a scalar ≥ 0")
    return _forget(config, params, transitions, max_samples, density_threshold)


@partial(jax.jit, static_argnums=0)
def _forget(config, params, t, max_samples, density_threshold):
    rho = _density(config, params, t)
    if density_threshold is None:
        threshold = jnp.nanmedian(jnp.where(t.valid, rho, jnp.nan))
    else:
        threshold = jnp.asarray(density_threshold, rho.dtype)
    over = t.valid & (rho > threshold)
    excess = jnp.maximum(fqi.n_valid(t) - jnp.asarray(max_samples, jnp.int32), 0)
    # Removal order: oversampled (oldest first), then other valid (oldest first), invalid last.
    group = jnp.where(over, 0, jnp.where(t.valid, 1, 2))
    order = jnp.lexsort((t.stamp, group))
    rank = jnp.zeros_like(t.stamp).at[order].set(jnp.arange(t.stamp.shape[0], dtype=t.stamp.dtype))
    drop = t.valid & (rank < excess)
    return t.replace(valid=t.valid & ~drop, stamp=jnp.where(drop, -1, t.stamp))
