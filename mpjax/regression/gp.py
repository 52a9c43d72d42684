"""Exact Gaussian-process regression on a fixed-capacity state: posterior, gradients, evidence, fitting.

Notation (one GP; N_max the capacity, n ≤ N_max the points held, d the input dimension):

  y_1 … y_n       inputs (n, d) — the grasps tried so far in the grasping paper (``state.x``)
  t               targets (n,) — their rewards (``state.y``);  m the constant prior mean
  k(x, y)         σ_a² exp(−½ (x − y)ᵀ W (x − y)),  W = diag(1/ℓ²)   (ARD RBF, grasping §2.2)
  C               K + σ_s² I (+ ε I, the jitter),  K_ij = k(y_i, y_j);  C = L Lᵀ (Cholesky)
  r = t − m,  z = L⁻¹ r,  α = C⁻¹ r = L⁻ᵀ z,  k_x = (k(x, y_i))_i

  μ(x)  = m + k_xᵀ α                                         (RW Eq. 2.25; grasping §2.2)
  v(x)  = σ_a² − k_xᵀ C⁻¹ k_x = σ_a² − ‖L⁻¹ k_x‖²            (RW Eq. 2.26; grasping §2.2)
  σ(x)  = √v(x)
  ∇μ(x) = Σ_j α_j ∇k(x, y_j),   ∇k(x, y) = −W (x − y) k(x, y)  (grasping §2.4)
  ∇v(x) = −2 Σ_j (C⁻¹ k_x)_j ∇k(x, y_j),   ∇σ = ∇v / (2σ)      (grasping §2.4)
  log p(t | X) = −½ zᵀz − Σ_i log L_ii − (n/2) log 2π          (RW Eq. 2.30, Alg. 2.1)

Fixed capacity (so that adding points never changes a shape or recompiles): the state holds
(N_max, d) inputs, a count n and the mask i < n. Unused slots hold zeros; the factor is
block-diagonal, L = [[L_n, 0], [0, I]], so that every formula above runs over all N_max slots
with the unused ones contributing exactly nothing (k_x is masked to 0 there, z and α are 0).

Adding one point (:func:`add`, ``Config.update``):

* ``"rank_one"`` — append a row to the factor, O(N_max²): with k = k(X, x_new) (masked),
  l = L⁻¹ k, δ² = σ_a² + σ_s² + ε − lᵀl, the new row of L is [lᵀ, δ] and the new entry of z is
  (r_new − lᵀz)/δ; α' = α − (L⁻ᵀ l) z_n/δ on the old slots and z_n/δ on slot n (one back
  substitution with the old factor; Cholesky append, Seeger 2004).
* ``"refactor"`` — rebuild C and factorise it again with the jitter ladder, O(N_max³).

Measured (``mpjax bench regression``, the ``add`` rows; BENCHMARKS.md has the table): the
rank-one append is the faster one — at N_max = 1000 on one CPU core about 1.3 ms against
14–17 ms in float64 and 1.0 ms against 7.5–9 ms in float32 (8–13×), and its lead grows
linearly with N_max. It is the default. Its cost is memory traffic: two triangular solves
with the old factor and one copy of the factor (none when ``jit`` donates the state or
``add`` runs inside a ``scan``).

Jitter escalation (:func:`condition`): a static ladder ε ∈ ``Config.jitters`` (relative to
σ_a² + σ_s²) is tried in order and the first ε whose factor is finite is kept. The first try
(ε = 0) is made outside any loop; only when its factor fails an O(N) check of the diagonal (a
failed potrf is NaN everywhere, and a non-finite entry of C reaches the diagonal) does a
``lax.cond`` enter the ``lax.while_loop`` over the rest of the ladder. Costs on the CPU
(measured, the ``regression`` benchmark's work, one core): a while loop in the success path
costs even when it runs no iteration — about a quarter of the call at N = 1000 — and the
``cond`` that replaces it one copy of the factor. Layout: LAPACK's potrf writes L
column-major and trsm reads it so, but XLA laid a factor that crosses a loop out row-major
(after the triangle mask of ``jax.lax.linalg.cholesky``, which it hoists out of the loop),
which cost a transposing pass over the N×N factor, strided writes — at N = 4000 the call
was 0.72–0.83× tinygp's speed, and is 0.98–1.1× now (d = 1). So on the CPU the factor is pinned column-major
(``with_layout_constraint``) where potrf makes it and the solves of :func:`condition` use it
as L (``lower=True``): after potrf one straight pass is left, the mask-and-NaN select inside
``jax.lax.linalg.cholesky`` that tinygp pays too. Functions that take a state from outside
(:func:`predict`, :func:`posterior`, :func:`add`) receive a row-major L and pose their
solves on U = Lᵀ, whose column-major layout is those bytes, so they copy nothing; a state
returned from ``jit`` costs one transposing copy on the way out (as the old transposing
pass did). Other platforms keep XLA's own layouts. An ``optimization_barrier`` keeps XLA
from hoisting K out of the loop, which would keep C alive past the in-place factorisation
and cost a copy of it.

The factor is differentiable (a custom JVP, dL = L Φ(L⁻¹ dC L⁻ᵀ), Φ = lower triangle with
half the diagonal; the chosen jitter is treated as a constant); :func:`fit` differentiates
the evidence in closed form instead (RW Eq. 5.9, one C⁻¹ from the factor per evaluation).

Choices where the texts are silent (grasping spec §2.2 marks the GP equations [R]):

* hyperparameters are stored as variances, σ_a² (``signal_var``, default 0.75² = 0.5625, the
  paper's σ_a) and σ_s² (``noise_var``, default 0.1²/12 ≈ 8.3·10⁻⁴, the spec's [P] benchmark
  value), and per-dimension length scales ℓ (W = diag(1/ℓ²)); a constant prior mean m
  (default 0, the paper's prior);
* v(x) is the latent variance (``include_noise=True`` adds σ_s²) and is clamped at ≥ 0;
  ∇σ is set to 0 where σ = 0;
* jitter ladder (0, 1e-9, 1e-7, 1e-5, 1e-3, 1e-1)·(σ_a² + σ_s²); the rank-one append floors
  δ² at max(first positive ladder jitter, 100·eps)·(σ_a² + σ_s²) — a local jitter on the new
  point only, the size of the ladder's first escalation — so that a duplicate input with
  σ_s² = 0 keeps the factor finite (the two update methods then differ slightly: the
  refactorisation puts its jitter on every point);
* inside ``jit`` a full state ignores further points (``add`` is a no-op once n = N_max);
  with a concrete count it raises ``ValueError``;
* :func:`fit` works on θ = (log σ_a², log ℓ, log σ_s², and m if asked), scikit-learn's
  parametrisation. Default: optax's L-BFGS with its zoom (Wolfe) line search in one
  ``lax.while_loop``, stopped as scipy's L-BFGS-B stops by default (largest projected gradient
  component ≤ 10⁻⁵, relative decrease ≤ 2.2·10⁻⁹ — at least the dtype's eps — or the iteration
  limit); a failed line search restarts from a steepest-descent step once, a second failure
  ends the run unconverged. Bounds by clipping the log-parameters after each step (the
  gradient test then ignores components that push out through an active bound). Measured
  (``mpjax bench regression``, the fit rows, one CPU core): on a d = 3, N = 150 problem it
  reaches scikit-learn's optimum to 10⁻¹² relative in 14 iterations and, once compiled, runs
  4.4× faster than ``GaussianProcessRegressor.fit`` and 2.3× faster than tinygp + scipy's
  L-BFGS-B; compiling it takes about 6 s (Adam's fit: 3.3 s, and 0.29 s to run 300 steps).
  ``method="adam"`` keeps the fixed-step Adam
  (``lax.scan``, ``learning_rate``). Both return the iterate with the largest log marginal
  likelihood seen (non-finite values count as −∞, non-finite gradients as 0).

References: O. Kroemer, R. Detry, J. Piater, J. Peters, "Combining active learning and
reactive control for robot grasping", RAS 58 (2010), §2.2–2.4 (spec grasping_cgb_reactive
§2.2); C. Rasmussen, C. Williams, *Gaussian Processes for Machine Learning* (MIT Press 2006),
§2.2, §5.4, Alg. 2.1 ("RW"); M. Seeger, "Low rank updates for the Cholesky decomposition"
(tech. report 2004); I. Murray, "Differentiation of the Cholesky decomposition" (2016);
R. Byrd, P. Lu, J. Nocedal, C. Zhu, "A limited memory algorithm for bound constrained
optimization", SIAM J. Sci. Comput. 16 (1995) (L-BFGS-B, the stopping rules of :func:`fit`).
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math

import jax
import jax.numpy as jnp
import numpy as np
import optax
from jax.experimental.layout import Layout, with_layout_constraint
from jax.scipy.linalg import solve_triangular
from jax.typing import ArrayLike, DTypeLike

from mpjax._checks import (
    check_choice,
    check_finite,
    check_float,
    check_int,
    check_nonnegative,
    check_positive,
    concrete,
    real_array,
    real_scalar_or_array,
)
from mpjax._struct import config_dataclass, pytree_dataclass
from mpjax.regression import kernels

__all__ = [
    "Config",
    "FitConfig",
    "Params",
    "Posterior",
    "State",
    "add",
    "condition",
    "fit",
    "init",
    "log_marginal_likelihood",
    "make_params",
    "posterior",
    "predict",
    "refit",
    "ucb",
]

JITTERS = (0.0, 1e-9, 1e-7, 1e-5, 1e-3, 1e-1)
UPDATES = ("rank_one", "refactor")
FIT_METHODS = ("lbfgs", "adam")
SIGMA_A = 0.75  # grasping §2.2
NOISE_VAR = 0.1**2 / 12  # grasping spec §2.2 [P], benchmark value
_HIGHEST = jax.lax.Precision.HIGHEST  # no TF32 on a GPU for the few products of the posterior


# ---------------------------------------------------------------------------------------
# Containers


@config_dataclass
class Config:
    """Static description of a GP state.

    Attributes:
      n_dims: d, input dimension.
      capacity: N_max, the most points the state can hold.
      jitters: the jitter ladder, relative to σ_a² + σ_s², tried in order (non-decreasing, ≥ 0).
      update: how :func:`add` updates the factor: ``"rank_one"`` (O(N²)) or ``"refactor"`` (O(N³)).
    """

    n_dims: int
    capacity: int
    jitters: tuple[float, ...] = JITTERS
    update: str = "rank_one"

    def __post_init__(self) -> None:
        for name in ("n_dims", "capacity"):
            check_int(f"gp.Config.{name}", getattr(self, name), 1)
        jit = self.jitters
        if (
            not isinstance(jit, tuple)
            or not jit
            or not all(isinstance(j, int | float) and math.isfinite(j) and j >= 0 for j in jit)
            or any(b < a for a, b in itertools.pairwise(jit))
        ):
            raise ValueError(f"gp.Config.jitters={jit!r} must be a non-empty tuple of non-decreasing finite floats ≥ 0")
        check_choice("gp.Config.update", self.update, UPDATES)


@pytree_dataclass
class Params:
    """Hyperparameters (differentiable, vmappable).

    Attributes:
      signal_var: () σ_a², the prior variance k(x, x).
      lengthscale: (d,) ℓ, per-dimension length scales; W = diag(1/ℓ²).
      noise_var: () σ_s², homoscedastic observation-noise variance.
      mean: () m, the constant prior mean.
    """

    signal_var: jax.Array
    lengthscale: jax.Array
    noise_var: jax.Array
    mean: jax.Array

    @property
    def metric(self) -> jax.Array:
        """(d,) W = 1/ℓ², the diagonal metric of :func:`mpjax.regression.kernels.rbf`."""
        return 1.0 / jnp.square(self.lengthscale)


@pytree_dataclass
class State:
    """A GP conditioned on up to N_max points (a pytree: vmap it for many GPs).

    Attributes:
      params: the hyperparameters the factor was computed with.
      x: (N_max, d) inputs; zeros in unused slots.
      y: (N_max,) targets; zeros in unused slots.
      count: () int32 n, the slots 0 … n−1 are in use.
      chol: (N_max, N_max) lower Cholesky factor L of C (identity block on unused slots).
      white: (N_max,) z = L⁻¹ (t − m).
      alpha: (N_max,) α = C⁻¹ (t − m).
      jitter: () the absolute jitter ε added to C's diagonal.
    """

    params: Params
    x: jax.Array
    y: jax.Array
    count: jax.Array
    chol: jax.Array
    white: jax.Array
    alpha: jax.Array
    jitter: jax.Array

    @property
    def capacity(self) -> int:
        return self.x.shape[-2]

    @property
    def mask(self) -> jax.Array:
        """(N_max,) bool, True for the slots in use."""
        return jnp.arange(self.capacity) < self.count


@pytree_dataclass
class Posterior:
    """Posterior at one query and its gradients with respect to the query.

    Attributes:
      mean, var, std: () μ(x), v(x), σ(x).
      grad_mean, grad_var, grad_std: (d,) ∇μ, ∇v, ∇σ.
    """

    mean: jax.Array
    var: jax.Array
    std: jax.Array
    grad_mean: jax.Array
    grad_var: jax.Array
    grad_std: jax.Array


@config_dataclass
class FitConfig:
    """Hyperparameter fitting: maximise the log marginal likelihood (:func:`fit`).

    Attributes:
      method: ``"lbfgs"`` (default; optax's L-BFGS with its zoom line search in one
        ``lax.while_loop``, stopped by ``gtol``/``ftol``) or ``"adam"`` (a fixed number of
        Adam steps in ``lax.scan``).
      steps: L-BFGS: the most iterations; Adam: the number of steps.
      learning_rate: Adam step size on the log-parameters (unused by L-BFGS).
      gtol: L-BFGS stops once the largest |∂(−log p)/∂θ_i| (projected onto the bounds) is ≤
        gtol, θ the fitted log-parameters (scipy L-BFGS-B's ``pgtol``, 1e-5).
      ftol: L-BFGS stops once the relative decrease (f_k − f_{k+1}) / max(|f_k|, |f_{k+1}|, 1)
        of f = −log p is ≤ ftol (scipy L-BFGS-B's ``factr`` · eps = 1e7 · 2.2e-16).
      memory: L-BFGS memory, the number of (step, gradient change) pairs kept (scipy's m, 10).
      linesearch_steps: the most zoom line-search steps per L-BFGS iteration.
      fit_signal_var, fit_lengthscale, fit_noise_var, fit_mean: which parameters move.
      signal_var_bounds, lengthscale_bounds, noise_var_bounds: optional (low, high), 0 < low < high,
        in natural units (variances, length scale); the iterate is clipped into them.
    """

    method: str = "lbfgs"
    steps: int = 200
    learning_rate: float = 0.05
    gtol: float = 1e-5
    ftol: float = 1e7 * 2.220446049250313e-16
    memory: int = 10
    linesearch_steps: int = 20
    fit_signal_var: bool = True
    fit_lengthscale: bool = True
    fit_noise_var: bool = True
    fit_mean: bool = False
    signal_var_bounds: tuple[float, float] | None = None
    lengthscale_bounds: tuple[float, float] | None = None
    noise_var_bounds: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        check_choice("FitConfig.method", self.method, FIT_METHODS)
        check_int("FitConfig.steps", self.steps, 1)
        check_int("FitConfig.memory", self.memory, 1)
        check_int("FitConfig.linesearch_steps", self.linesearch_steps, 1)
        check_float("FitConfig.learning_rate", self.learning_rate, 0.0)
        for name in ("gtol", "ftol"):
            check_float(f"FitConfig.{name}", getattr(self, name), 0.0, low_open=False)
        if not any(getattr(self, f"fit_{name}") for name in ("signal_var", "lengthscale", "noise_var", "mean")):
            raise ValueError("FitConfig: every fit_* flag is False; allowed: at least one parameter to fit")
        for name in ("signal_var_bounds", "lengthscale_bounds", "noise_var_bounds"):
            b = getattr(self, name)
            if b is None:
                continue
            if not (
                isinstance(b, tuple)
                and len(b) == 2
                and all(isinstance(v, int | float) and math.isfinite(v) for v in b)
                and 0 < b[0] < b[1]
            ):
                raise ValueError(f"FitConfig.{name}={b!r} must be None or a tuple (low, high) with 0 < low < high")


# ---------------------------------------------------------------------------------------
# Validation


def _check_params(params: Params, d: int) -> None:
    for name in ("signal_var", "noise_var", "mean"):
        shape = jnp.shape(getattr(params, name))
        if shape != ():
            raise ValueError(f"gp.Params.{name} has shape {shape}; allowed: () (a scalar)")
    if jnp.shape(params.lengthscale) != (d,):
        raise ValueError(f"gp.Params.lengthscale has shape {jnp.shape(params.lengthscale)}; allowed: ({d},)")
    check_positive("gp.Params.signal_var", params.signal_var)
    check_positive("gp.Params.lengthscale", params.lengthscale)
    check_nonnegative("gp.Params.noise_var", params.noise_var)
    mean = concrete(params.mean)
    if mean is not None and not np.all(np.isfinite(mean)):
        raise ValueError(f"gp.Params.mean={mean.tolist()!r} must be finite")


def _check_query(state: State, xq: ArrayLike, ndim: int, name: str) -> jax.Array:
    xq = jnp.asarray(xq)
    d = state.x.shape[-1]
    want = "(d,)" if ndim == 1 else "(Q, d)"
    if xq.ndim != ndim or xq.shape[-1] != d:
        raise ValueError(f"{name} has shape {xq.shape}; allowed: {want} with d={d}, the GP's input dimension")
    return xq


def _check_count(count: ArrayLike, capacity: int, name: str, limit: int | None = None) -> None:
    value = concrete(count)
    limit = capacity if limit is None else limit
    if value is not None and not (value.shape == () and np.isfinite(value) and 0 <= int(value) <= limit):
        raise ValueError(f"{name}={value!r} must be a scalar integer in [0, {limit}] (capacity N_max={capacity})")


# ---------------------------------------------------------------------------------------
# Parameters


def make_params(
    n_dims: int,
    signal_var: ArrayLike = SIGMA_A**2,
    lengthscale: ArrayLike = 1.0,
    noise_var: ArrayLike = NOISE_VAR,
    mean: ArrayLike = 0.0,
    dtype: DTypeLike | None = None,
) -> Params:
    """Build and validate :class:`Params`.

    Args:
      n_dims: d.
      signal_var: σ_a² > 0 (default 0.75², grasping §2.2).
      lengthscale: ℓ > 0, a scalar (shared) or (d,).
      noise_var: σ_s² ≥ 0 (default 0.1²/12).
      mean: the constant prior mean m.
      dtype: array dtype (default: JAX's default float).

    Returns:
      The parameters; ``lengthscale`` has shape (d,), the others ().
    """
    dtype = dtype or jnp.asarray(0.0).dtype
    ls = real_scalar_or_array("lengthscale", lengthscale, dtype)
    if ls.ndim > 1 or (ls.ndim == 1 and ls.shape != (n_dims,)):
        raise ValueError(f"lengthscale has shape {ls.shape}; allowed: () or ({n_dims},)")
    params = Params(
        signal_var=real_scalar_or_array("signal_var", signal_var, dtype),
        lengthscale=jnp.broadcast_to(ls, (n_dims,)),
        noise_var=real_scalar_or_array("noise_var", noise_var, dtype),
        mean=real_scalar_or_array("mean", mean, dtype),
    )
    _check_params(params, n_dims)
    return params


# ---------------------------------------------------------------------------------------
# Factorisation with jitter escalation


def _lsolve(chol, b):
    """L⁻¹ b for the lower factor L of a state (row-major), b (N,) or (N, K).

    Solved as Uᵀ x = b with U = Lᵀ: a row-major L is a column-major U, the layout LAPACK's
    trsm takes, so XLA passes the factor without a transposing copy.
    """
    return solve_triangular(chol.T, b, lower=False, trans="T")


def _ltsolve(chol, b):
    """L⁻ᵀ b (the back substitution), through U = Lᵀ as :func:`_lsolve`."""
    return solve_triangular(chol.T, b, lower=False)


_COLUMN_MAJOR = Layout(major_to_minor=(1, 0))


def _pin(chol):
    """A fresh factor kept column-major on the CPU (module docstring, "Layout"); as is elsewhere."""
    return jax.lax.platform_dependent(chol, cpu=lambda c: with_layout_constraint(c, _COLUMN_MAJOR), default=lambda c: c)


def _fsolve(chol, b, trans: str = "N"):
    """L⁻¹ b (``trans="N"``) or L⁻ᵀ b (``"T"``) with a factor fresh from :func:`_factor`.

    On the CPU that factor is column-major (:func:`_pin`), so it is passed to trsm as L;
    elsewhere the solve is posed on U = Lᵀ as before.
    """
    other = "N" if trans == "T" else "T"
    return jax.lax.platform_dependent(
        chol,
        b,
        cpu=lambda c, v: solve_triangular(c, v, lower=True, trans=trans),
        default=lambda c, v: solve_triangular(c.T, v, lower=False, trans=other),
    )


def _covariance(params: Params, x, mask, extra=0.0):
    """(N_max, N_max) C = K + (σ_s² + extra) I on the used slots, identity on the unused ones.

    The diagonal is set exactly (the norm expansion makes q_ii only ≈ 0) by an O(N) scatter
    (measured: faster on the CPU than a select on i = j fused into the kernel's pass).
    """
    n = x.shape[0]
    maskf = mask.astype(x.dtype)
    k = kernels.rbf_matrix(x, x, params.metric, params.signal_var)
    k = k * maskf[:, None] * maskf[None, :]
    idx = jnp.arange(n)
    return k.at[idx, idx].set(jnp.where(mask, params.signal_var + params.noise_var + extra, 1.0))


def _chol(c):
    # C is symmetric by construction and potrf reads one triangle: no symmetrisation pass
    return jax.lax.linalg.cholesky(c, symmetrize_input=False)


def _finite(chol):
    # O(N): a failed potrf returns NaN everywhere, and a non-finite entry of C reaches the diagonal
    return jnp.all(jnp.isfinite(jnp.diagonal(chol)))


def _factor_impl(jitters: tuple[float, ...], params: Params, x, mask):
    scale = jax.lax.stop_gradient(_scale(params))
    chol0 = _pin(_chol(_covariance(params, x, mask, jitters[0] * scale if jitters[0] else 0.0)))
    if len(jitters) == 1:
        return chol0, jnp.asarray(jitters[0], scale.dtype) * scale
    ladder = jnp.asarray(jitters[1:], scale.dtype) * scale

    def body(carry):
        i, _, _ = carry
        # The barrier keeps XLA from hoisting K out of the loop: a K alive after the first
        # (in-place) factorisation would cost a copy of C on every try.
        xb, jitter = jax.lax.optimization_barrier((x, ladder[i]))
        chol = _pin(_chol(_covariance(params, xb, mask, jitter)))
        return i + 1, chol, _finite(chol)

    def cond(carry):
        i, _, ok = carry
        return jnp.logical_and(jnp.logical_not(ok), i < ladder.shape[0])

    def escalate(chol):
        # starts from the real test, not from "failed": under vmap both branches run, and the
        # loop then runs only while some member of the batch needs it
        i, chol, _ = jax.lax.while_loop(cond, body, (jnp.int32(0), chol, _finite(chol)))
        return chol, jnp.where(i == 0, jitters[0] * scale, ladder[jnp.maximum(i - 1, 0)])

    def keep(chol):
        return chol, jnp.asarray(jitters[0], scale.dtype) * scale

    # the loop sits in the failure branch (module docstring: a while loop in the success path
    # costs about a quarter of the call at N = 1000 on the CPU even when it runs no iteration)
    return jax.lax.cond(_finite(chol0), keep, escalate, chol0)


@functools.partial(jax.custom_jvp, nondiff_argnums=(0,))
def _factor(jitters, params, x, mask):
    """(L, ε): Cholesky factor of C + ε I for the first ε of the ladder giving a finite factor."""
    return _factor_impl(jitters, params, x, mask)


@_factor.defjvp
def _factor_jvp(jitters, primals, tangents):
    params, x, mask = primals
    dparams, dx, _ = tangents
    chol, jitter = _factor_impl(jitters, params, x, mask)
    _, dc = jax.jvp(lambda p, xx: _covariance(p, xx, mask), (params, x), (dparams, dx))
    # Murray (2016): dL = L Φ(L⁻¹ dC L⁻ᵀ), Φ = lower triangle with the diagonal halved; the
    # chosen jitter is piecewise constant in the parameters.
    tmp = _fsolve(chol, dc)  # L⁻¹ dC
    tmp = _fsolve(chol, tmp.T).T  # L⁻¹ dC L⁻ᵀ (dC symmetric)
    phi = jnp.tril(tmp) - 0.5 * jnp.diag(jnp.diagonal(tmp))
    return (chol, jitter), (jnp.matmul(chol, phi, precision=_HIGHEST), jnp.zeros_like(jitter))


def _scale(params: Params):
    return params.signal_var + params.noise_var


# ---------------------------------------------------------------------------------------
# Building and updating states


def init(config: Config, params: Params) -> State:
    """An empty GP state (n = 0) with capacity ``config.capacity``.

    Args:
      config: static sizes.
      params: hyperparameters.

    Returns:
      The state; predictions are the prior (μ = m, v = σ_a²).
    """
    _check_params(params, config.n_dims)
    dtype = jnp.result_type(params.signal_var)
    cap = config.capacity
    return State(
        params=params,
        x=jnp.zeros((cap, config.n_dims), dtype),
        y=jnp.zeros((cap,), dtype),
        count=jnp.zeros((), jnp.int32),
        chol=jnp.eye(cap, dtype=dtype),
        white=jnp.zeros((cap,), dtype),
        alpha=jnp.zeros((cap,), dtype),
        jitter=jnp.zeros((), dtype),
    )


def condition(config: Config, params: Params, x: ArrayLike, y: ArrayLike, count: ArrayLike | None = None) -> State:
    """Condition the GP on data: build C, factor it with jitter escalation, solve for α.

    Differentiable with respect to ``params`` (and the data).

    Args:
      config: static sizes and the jitter ladder.
      params: hyperparameters.
      x: (n, d) inputs, n ≤ N_max.
      y: (n,) targets.
      count: () number of leading rows of x that are data (≤ n); default n. May be traced.

    Returns:
      The state with the data in slots 0 … count−1 (traced data: rows with a NaN/inf input or
      target dropped, the others in order, count reduced).
    """
    x, y = real_array("x", x), real_array("y", y)
    cap, d = config.capacity, config.n_dims
    if x.ndim != 2 or x.shape[1] != d:
        raise ValueError(f"x has shape {x.shape}; allowed: (n, {d}) with n ≤ capacity {cap}")
    if x.shape[0] > cap:
        raise ValueError(f"x has {x.shape[0]} rows; the capacity N_max={cap} is exceeded")
    if y.shape != (x.shape[0],):
        raise ValueError(f"y has shape {y.shape}; allowed: ({x.shape[0]},), one target per row of x {x.shape}")
    _check_params(params, d)
    n = x.shape[0]
    if count is None:
        count = n
    _check_count(count, cap, "count", limit=n)
    used = concrete(count)
    if used is not None:  # the data in use (rows past count may be anything)
        check_finite("x", x[: int(used)])
        check_finite("y", y[: int(used)])
    count = jnp.asarray(count, jnp.int32)
    dtype = jnp.result_type(params.signal_var)
    x, y = x.astype(dtype), y.astype(dtype)
    # traced data (the concrete check above refuses them): a row with a NaN/inf input or target
    # is dropped (the finite rows move to the front, in order; count shrinks), where one inf
    # target made every prediction NaN
    ok = (jnp.arange(n) < count) & jnp.all(jnp.isfinite(x), axis=1) & jnp.isfinite(y)
    order = jnp.argsort(~ok, stable=True)
    x, y, count = x[order], y[order], jnp.sum(ok).astype(jnp.int32)
    mask = jnp.arange(cap) < count
    x = jnp.where(mask[:, None], jnp.pad(x, ((0, cap - n), (0, 0))), 0.0)
    y = jnp.where(mask, jnp.pad(y, (0, cap - n)), 0.0)
    chol, jitter = _factor(config.jitters, params, x, mask)
    resid = jnp.where(mask, y - params.mean, 0.0)
    white = _fsolve(chol, resid)
    alpha = _fsolve(chol, white, "T")
    return State(params=params, x=x, y=y, count=count, chol=chol, white=white, alpha=alpha, jitter=jitter)


def refit(config: Config, state: State, params: Params | None = None) -> State:
    """Refactorise a state from its data, optionally with new hyperparameters (O(N_max³)).

    Args:
      config: as for :func:`condition`.
      state: the state whose data are kept.
      params: new hyperparameters (default: ``state.params``).

    Returns:
      The new state.
    """
    params = state.params if params is None else params
    return condition(config, params, state.x, state.y, state.count)


def add(config: Config, state: State, x: ArrayLike, y: ArrayLike) -> State:
    """Add one data point, by a rank-one Cholesky append or a refactorisation (``config.update``).

    Shapes never change, so a jitted ``add`` never recompiles. Inside ``jit`` a full state
    (n = N_max), or a point with a NaN/inf input or target, is returned unchanged.

    Args:
      config: static sizes; ``config.update`` picks the method.
      state: the current state.
      x: (d,) the new input.
      y: () its target.

    Returns:
      The state with n + 1 points.
    """
    x, y = jnp.asarray(x), jnp.asarray(y)
    cap, d = config.capacity, config.n_dims
    if state.x.shape != (cap, d):
        raise ValueError(f"state.x has shape {state.x.shape}; config wants ({cap}, {d})")
    if x.shape != (d,):
        raise ValueError(f"x has shape {x.shape}; allowed: ({d},), the GP's input dimension")
    if y.shape != ():
        raise ValueError(f"y has shape {y.shape}; allowed: () (one target)")
    value = concrete(state.count)
    if value is not None and int(value) >= cap:
        raise ValueError(f"state.count={int(value)}: the capacity N_max={cap} is exceeded by adding a point")
    dtype = state.x.dtype
    x, y = x.astype(dtype), y.astype(dtype)
    n = state.count
    # a NaN/inf input or target is not added (the state is returned unchanged, as a full one):
    # one inf target made every later prediction NaN
    bad = ~(jnp.all(jnp.isfinite(x)) & jnp.isfinite(y))
    if config.update == "rank_one":
        return _append(config, state, jnp.where(bad, 0.0, x), jnp.where(bad, 0.0, y), skip=bad)
    new = condition(config, state.params, state.x.at[n].set(x), state.y.at[n].set(y), n + 1)
    full = (n >= cap) | bad
    return jax.tree_util.tree_map(lambda old, nw: jnp.where(full, old, nw), state, new)


def _append_floor(config: Config, dtype) -> float:
    """Relative floor of δ² in the append: the first positive ladder jitter, at least 100 eps."""
    positive = [j for j in config.jitters if j > 0]
    return max([100.0 * float(jnp.finfo(dtype).eps), *positive[:1]])


def _append(config: Config, state: State, x, y, skip: jax.Array | bool = False) -> State:
    """Rank-one Cholesky append of one point in slot n (module docstring), O(N_max²).

    A full state (or ``skip``: a non-finite point) is left unchanged by gating the O(N)
    pieces (row n, z_n, x_n, t_n, n), not by a select over the whole factor.
    """
    p, n, mask = state.params, state.count, state.mask
    full = (n >= state.capacity) | skip
    slot_n = jnp.minimum(n, state.capacity - 1)  # a full state rewrites its last row unchanged
    kvec = jax.vmap(kernels.rbf, (None, 0, None, None))(x, state.x, p.metric, p.signal_var)
    kvec = jnp.where(mask, kvec, 0.0)
    # l = L⁻¹ k; its entries on unused slots (n included) are 0 (identity block, zero rhs).
    l = _lsolve(state.chol, kvec)
    scale = _scale(p)
    floor = _append_floor(config, state.x.dtype) * scale
    delta = jnp.sqrt(jnp.maximum(p.signal_var + p.noise_var + state.jitter - jnp.dot(l, l), floor))
    slot = jnp.arange(state.capacity) == n
    row = jnp.where(full, state.chol[slot_n], jnp.where(slot, delta, l))
    chol = state.chol.at[slot_n].set(row)
    z_new = (y - p.mean - jnp.dot(l, state.white)) / delta
    white = jnp.where(slot & ~full, z_new, state.white)  # a skipped point's slot n stays unused (z_n = 0)
    # α' = L'⁻ᵀ z' with L'⁻ᵀ = [[L⁻ᵀ, −L⁻ᵀl/δ], [0, 1/δ]]: α' = α − (L⁻ᵀ l) z_n/δ + e_n z_n/δ.
    # Solving with the old factor (not the updated one) spares XLA a second copy of it.
    a_new = jnp.where(full, 0.0, z_new / delta)
    alpha = state.alpha - _ltsolve(state.chol, l) * a_new + jnp.where(slot, a_new, 0.0)
    return dataclasses.replace(
        state,
        x=state.x.at[slot_n].set(jnp.where(full, state.x[slot_n], x)),
        y=state.y.at[slot_n].set(jnp.where(full, state.y[slot_n], y)),
        count=jnp.where(full, n, n + 1),
        chol=chol,
        white=white,
        alpha=alpha,
    )


# ---------------------------------------------------------------------------------------
# Posterior and evidence


def log_marginal_likelihood(state: State) -> jax.Array:
    """log p(t | X, θ) of the state's data (RW Eq. 2.30), from the cached factor.

    Args:
      state: a conditioned state.

    Returns:
      () the log marginal likelihood (0 for n = 0).
    """
    # Unused slots have L_ii = 1 and z_i = 0: they add nothing.
    logdet = jnp.sum(jnp.log(jnp.diagonal(state.chol)))
    n = state.count.astype(state.white.dtype)
    return -0.5 * jnp.dot(state.white, state.white) - logdet - 0.5 * n * math.log(2 * math.pi)


def predict(state: State, xq: ArrayLike, include_noise: bool = False) -> tuple[jax.Array, jax.Array]:
    """Posterior mean and variance at a batch of queries (RW Eqs. 2.25–2.26).

    Under ``jit``, the variance's O(N_max² Q) triangular solve is dropped when only the mean
    is used.

    Args:
      state: a conditioned state.
      xq: (Q, d) queries.
      include_noise: add σ_s² to the variance (predictive variance of a new target).

    Returns:
      (mean (Q,), var (Q,)), var clamped at ≥ 0.
    """
    xq = _check_query(state, xq, 2, "xq")
    p = state.params
    kq = kernels.rbf_matrix(xq.astype(state.x.dtype), state.x, p.metric, p.signal_var)  # (Q, N_max)
    kq = jnp.where(state.mask[None, :], kq, 0.0)
    mean = p.mean + jnp.matmul(kq, state.alpha, precision=_HIGHEST)
    v = _lsolve(state.chol, kq.T)  # (N_max, Q)
    var = jnp.maximum(p.signal_var - jnp.sum(v * v, axis=0), 0.0)
    if include_noise:
        var = var + p.noise_var
    return mean, var


def posterior(state: State, x: ArrayLike, include_noise: bool = False) -> Posterior:
    """μ, v, σ at one query and their closed-form gradients (grasping §2.4).

    Vmap over x for many queries; the factor is shared.

    Args:
      state: a conditioned state.
      x: (d,) query.
      include_noise: add σ_s² to v (its gradient is unchanged).

    Returns:
      :class:`Posterior` with () values and (d,) gradients.
    """
    x = _check_query(state, x, 1, "x").astype(state.x.dtype)
    p, mask = state.params, state.mask
    kfun = jax.vmap(kernels.rbf, (None, 0, None, None))
    gfun = jax.vmap(kernels.rbf_grad, (None, 0, None, None))
    k = jnp.where(mask, kfun(x, state.x, p.metric, p.signal_var), 0.0)  # (N_max,)
    dk = jnp.where(mask[:, None], gfun(x, state.x, p.metric, p.signal_var), 0.0)  # (N_max, d)
    v = _lsolve(state.chol, k)
    beta = _ltsolve(state.chol, v)  # C⁻¹ k_x
    mean = p.mean + jnp.dot(k, state.alpha)
    var = jnp.maximum(p.signal_var - jnp.dot(v, v), 0.0)
    if include_noise:
        var = var + p.noise_var
    grad_mean = jnp.matmul(dk.T, state.alpha, precision=_HIGHEST)  # ∇μ = Σ_j α_j ∇k(x, y_j)
    grad_var = -2.0 * jnp.matmul(dk.T, beta, precision=_HIGHEST)  # ∇v = −2 Σ_j (C⁻¹k_x)_j ∇k(x, y_j)
    std = jnp.sqrt(var)
    positive = std > 0
    grad_std = jnp.where(positive, grad_var / (2.0 * jnp.where(positive, std, 1.0)), 0.0)
    return Posterior(mean=mean, var=var, std=std, grad_mean=grad_mean, grad_var=grad_var, grad_std=grad_std)


def ucb(state: State, x: ArrayLike, c: jax.Array | float = 1.0) -> tuple[jax.Array, jax.Array]:
    """Upper confidence bound M(x) = μ(x) + c σ(x) and its gradient (grasping §2.3: c = 1).

    Args:
      state: a conditioned state.
      x: (d,) query.
      c: () exploration weight.

    Returns:
      (M (), ∇M (d,)).
    """
    post = posterior(state, x)
    return post.mean + c * post.std, post.grad_mean + c * post.grad_std


# ---------------------------------------------------------------------------------------
# Hyperparameter fitting


_FIELDS = (
    ("signal_var", "fit_signal_var", "signal_var_bounds", True),
    ("lengthscale", "fit_lengthscale", "lengthscale_bounds", True),
    ("noise_var", "fit_noise_var", "noise_var_bounds", True),
    ("mean", "fit_mean", None, False),
)


def _to_theta(fit_config: FitConfig, params: Params) -> dict:
    theta = {}
    for name, flag, _, log in _FIELDS:
        if getattr(fit_config, flag):
            value = getattr(params, name)
            # σ_s² may start at 0; start its logarithm at a tiny value instead of −∞
            theta[name] = jnp.log(jnp.maximum(value, 1e-12 * params.signal_var)) if log else value
    return _project(fit_config, theta)


def _project(fit_config: FitConfig, theta: dict) -> dict:
    out = dict(theta)
    for name, _, bounds, _ in _FIELDS:
        b = getattr(fit_config, bounds) if bounds else None
        if b is not None and name in out:
            out[name] = jnp.clip(out[name], math.log(b[0]), math.log(b[1]))
    return out


def _from_theta(theta: dict, params: Params) -> Params:
    changes = {}
    for name, _, _, log in _FIELDS:
        if name in theta:
            changes[name] = jnp.exp(theta[name]) if log else theta[name]
    return dataclasses.replace(params, **changes)


@functools.partial(jax.custom_vjp, nondiff_argnums=(0,))
def _evidence(config: Config, params: Params, x, y, count):
    """log p(t | X, θ) of padded data (x (N_max, d), y (N_max,), n = count), for :func:`fit`.

    Differentiated in closed form (RW Eq. 5.9): ∂ log p/∂θ = ½ tr((ααᵀ − C⁻¹) ∂C/∂θ), the
    trace taken by one VJP of C(θ, X), and ∂ log p/∂m = Σ α_i, ∂ log p/∂t = −α — one C⁻¹
    from the factor instead of back-propagating through the factorisation's JVP (fewer
    N × N solves per step, and a smaller graph to compile for each of the line search's
    evaluation sites).
    """
    return log_marginal_likelihood(condition(config, params, x, y, count))


def _evidence_fwd(config: Config, params: Params, x, y, count):
    state = condition(config, params, x, y, count)
    return log_marginal_likelihood(state), (state, x)


def _evidence_bwd(config: Config, residuals, g):
    state, x = residuals
    mask, alpha = state.mask, state.alpha
    eye = jnp.eye(state.capacity, dtype=alpha.dtype)
    cinv = _fsolve(state.chol, _fsolve(state.chol, eye), "T")  # C⁻¹ (identity on unused slots)
    weight = 0.5 * g * (jnp.outer(alpha, alpha) - cinv)
    # the jitter is a constant of the parameters (module docstring): C's derivative without it
    _, vjp = jax.vjp(lambda p, xx: _covariance(p, xx, mask, jax.lax.stop_gradient(state.jitter)), state.params, x)
    params_bar, x_bar = vjp(weight)
    params_bar = dataclasses.replace(params_bar, mean=params_bar.mean + g * jnp.sum(alpha))
    return params_bar, x_bar, -g * alpha, None


_evidence.defvjp(_evidence_fwd, _evidence_bwd)


def _bounds(fit_config: FitConfig, theta: dict) -> tuple[dict, dict]:
    """Lower and upper bounds of the log-parameters, ±inf where there are none."""
    low, high = {}, {}
    for name, _, bounds, _ in _FIELDS:
        if name not in theta:
            continue
        b = getattr(fit_config, bounds) if bounds else None
        lo, hi = (math.log(b[0]), math.log(b[1])) if b is not None else (-math.inf, math.inf)
        low[name] = jnp.full_like(theta[name], lo)
        high[name] = jnp.full_like(theta[name], hi)
    return low, high


def _finite_grad(grads: dict) -> dict:
    return jax.tree_util.tree_map(lambda g: jnp.where(jnp.isfinite(g), g, 0.0), grads)


def _projected_grad_norm(theta: dict, grad: dict, low: dict, high: dict) -> jax.Array:
    """max_i |g_i| of the gradient of f = −log p, with the components that push the iterate
    out through an active bound dropped (L-BFGS-B's projected gradient)."""

    def proj(t, g, lo, hi):
        blocked = ((t <= lo) & (g > 0)) | ((t >= hi) & (g < 0))
        return jnp.max(jnp.abs(jnp.where(blocked, 0.0, g)))

    return jnp.max(jnp.stack(jax.tree_util.tree_leaves(jax.tree_util.tree_map(proj, theta, grad, low, high))))


def fit(config: Config, fit_config: FitConfig, state: State) -> tuple[State, dict]:
    """Fit hyperparameters to the state's data by maximising the log marginal likelihood.

    Starts from ``state.params`` and optimises log σ_a², log ℓ, log σ_s² (and m) as chosen
    by ``fit_config``: by default optax's L-BFGS (zoom line search) in one ``lax.while_loop``
    until the gradient or relative-decrease test of ``fit_config`` holds or ``steps``
    iterations are spent; with ``method="adam"`` a fixed number of Adam steps in
    ``lax.scan``. Jit it whole (config and fit_config static).

    Args:
      config: static sizes and the jitter ladder.
      fit_config: method, iteration limits and tolerances, which parameters move, bounds.
      state: a conditioned state (its data and starting parameters).

    Returns:
      (state refactorised with the best parameters seen, metrics) with metrics
      ``"lml"`` (steps,) the log marginal likelihood at the iterate each iteration starts
      from (NaN past the last L-BFGS iteration), ``"lml_init"`` (), ``"lml_best"`` (),
      ``"iterations"`` () int32 (Adam: ``steps``), ``"converged"`` () bool (L-BFGS: a
      stopping test held; Adam: the gradient test holds before the last step) and
      ``"grad_norm"`` () the largest projected gradient component at the last test.
    """
    _check_params(state.params, config.n_dims)
    base = state.params

    def neg_lml(theta):
        return -_evidence(config, _from_theta(theta, base), state.x, state.y, state.count)

    theta0 = _to_theta(fit_config, base)
    low, high = _bounds(fit_config, theta0)
    run = _fit_adam if fit_config.method == "adam" else _fit_lbfgs
    best_theta, trace, best_lml, iterations, converged, gnorm = run(fit_config, neg_lml, theta0, low, high)
    new = refit(config, state, _from_theta(best_theta, base))
    metrics = {
        "lml": trace,
        "lml_init": trace[0],
        "lml_best": best_lml,
        "iterations": iterations,
        "converged": converged,
        "grad_norm": gnorm,
    }
    return new, metrics


def _fit_adam(fit_config: FitConfig, neg_lml, theta0: dict, low: dict, high: dict):
    """A fixed number of Adam steps; the best iterate seen (non-finite values count as −∞)."""
    opt = optax.adam(fit_config.learning_rate)
    value_and_grad = jax.value_and_grad(neg_lml)

    def step(carry, _):
        theta, opt_state, best_theta, best_lml, _ = carry
        value, grads = value_and_grad(theta)
        lml = jnp.where(jnp.isfinite(value), -value, -jnp.inf)  # a failed evaluation is the worst
        better = lml > best_lml
        best_theta = jax.tree_util.tree_map(lambda a, b: jnp.where(better, a, b), theta, best_theta)
        best_lml = jnp.where(better, lml, best_lml)
        grads = _finite_grad(grads)
        gnorm = _projected_grad_norm(theta, grads, low, high)
        updates, opt_state = opt.update(grads, opt_state, theta)
        theta = _project_to(optax.apply_updates(theta, updates), low, high)
        return (theta, opt_state, best_theta, best_lml, gnorm), lml

    dtype = jnp.result_type(*jax.tree_util.tree_leaves(theta0))
    neg_inf = jnp.asarray(-jnp.inf, dtype)
    carry = (theta0, opt.init(theta0), theta0, neg_inf, jnp.asarray(jnp.inf, dtype))
    (_, _, best_theta, best_lml, gnorm), trace = jax.lax.scan(step, carry, None, length=fit_config.steps)
    return best_theta, trace, best_lml, jnp.asarray(fit_config.steps, jnp.int32), gnorm <= fit_config.gtol, gnorm


def _project_to(theta: dict, low: dict, high: dict) -> dict:
    return jax.tree_util.tree_map(jnp.clip, theta, low, high)


def _fit_lbfgs(fit_config: FitConfig, neg_lml, theta0: dict, low: dict, high: dict):
    """optax L-BFGS with the zoom line search in one ``lax.while_loop`` (optax's recipe).

    Each iteration costs one value-and-gradient (more only when the line search's first
    trial step fails): its last evaluation, at the new iterate, is read back from the
    optimiser state by ``optax.value_and_grad_from_state`` and is what the stopping tests
    use. With bounds, a step that leaves them is clipped back and the stored value is
    invalidated, so that the next iteration evaluates at the clipped point (the L-BFGS pairs
    are then taken between the points actually visited). A line search that fails (no step,
    or a larger f) restarts L-BFGS from a steepest-descent step once; a second failure in a
    row ends the run unconverged — L-BFGS-B's rule.
    """
    linesearch = optax.scale_by_zoom_linesearch(
        max_linesearch_steps=fit_config.linesearch_steps, initial_guess_strategy="one"
    )
    opt = optax.lbfgs(memory_size=fit_config.memory, linesearch=linesearch)

    def objective(theta):
        value = neg_lml(theta)
        return jnp.where(jnp.isnan(value), jnp.inf, value)  # a failed evaluation is the worst

    value_and_grad = optax.value_and_grad_from_state(objective)
    dtype = jnp.result_type(*jax.tree_util.tree_leaves(theta0))
    inf = jnp.asarray(jnp.inf, dtype)
    # below the dtype's resolution "no decrease" is convergence, not a failure (float32)
    ftol = max(fit_config.ftol, float(jnp.finfo(dtype).eps))
    leaves = jax.tree_util.tree_leaves

    def cond(carry):
        k, done = carry[2], carry[3]
        return jnp.logical_and(k < fit_config.steps, jnp.logical_not(done))

    def body(carry):
        theta, opt_state, k, _, _, restarted, trace, best_theta, best_f, gnorm = carry
        value, grad = value_and_grad(theta, state=opt_state)
        grad = _finite_grad(grad)
        trace = trace.at[k].set(-value)
        better = value < best_f
        best_theta = jax.tree_util.tree_map(lambda a, b: jnp.where(better, a, b), theta, best_theta)
        best_f = jnp.where(better, value, best_f)
        updates, new_state = opt.update(grad, opt_state, theta, value=value, grad=grad, value_fn=objective)
        stepped = optax.apply_updates(theta, updates)
        new = _project_to(stepped, low, high)
        moved = jnp.any(jnp.stack([jnp.any(a != b) for a, b in zip(leaves(stepped), leaves(new), strict=True)]))
        new_f = optax.tree.get(new_state, "value")
        stepsize = optax.tree.get(new_state, "learning_rate")
        ok = jnp.logical_and(stepsize > 0, new_f <= value)
        # the stopping tests at θ_{k+1} (scipy L-BFGS-B's): |projected ∇f|_∞ ≤ gtol, or a
        # relative decrease ≤ ftol; a clipped step has no valid value and is tested next time
        new_g = _finite_grad(optax.tree.get(new_state, "grad"))
        new_gnorm = _projected_grad_norm(new, new_g, low, high)
        scale = jnp.maximum(jnp.maximum(jnp.abs(value), jnp.abs(new_f)), 1.0)
        small = jnp.logical_or(new_gnorm <= fit_config.gtol, value - new_f <= ftol * scale)
        converged = jnp.logical_and(jnp.logical_and(ok, jnp.logical_not(moved)), small)
        failed = jnp.logical_and(jnp.logical_not(ok), restarted)
        new_state = optax.tree.set(new_state, value=jnp.where(moved, inf, new_f))
        # a failed line search: stay, and restart with an empty memory (one more evaluation)
        theta = jax.tree_util.tree_map(lambda a, b: jnp.where(ok, a, b), new, theta)
        opt_state = jax.tree_util.tree_map(lambda a, b: jnp.where(ok, a, b), new_state, opt.init(theta))
        gnorm = jnp.where(ok, jnp.where(moved, gnorm, new_gnorm), gnorm)
        done = jnp.logical_or(converged, failed)
        return theta, opt_state, k + 1, done, converged, jnp.logical_not(ok), trace, best_theta, best_f, gnorm

    trace0 = jnp.full((fit_config.steps,), jnp.nan, dtype)
    false = jnp.asarray(False)
    carry = (theta0, opt.init(theta0), jnp.int32(0), false, false, false, trace0, theta0, inf, inf)
    theta, opt_state, k, _, converged, _, trace, best_theta, best_f, gnorm = jax.lax.while_loop(cond, body, carry)
    # the last iterate has been evaluated (by the line search) but not yet compared
    last_f = optax.tree.get(opt_state, "value")
    better = last_f < best_f
    best_theta = jax.tree_util.tree_map(lambda a, b: jnp.where(better, a, b), theta, best_theta)
    return best_theta, trace, -jnp.where(better, last_f, best_f), k, converged, gnorm
