"""Gaussian kernels with a diagonal or full metric, their query gradients and pairwise matrices.

Notation (x, y ∈ ℝ^d two inputs; Δ = x − y; M a metric, positive semi-definite):

  q_M(x, y)   Δᵀ M Δ, the squared Mahalanobis distance. M is given either as a (d,) vector
              m (the diagonal, M = diag(m)) or as a full (d, d) matrix; a full matrix is used
              through its symmetric part S = ½(M + Mᵀ), which leaves q unchanged.

Two conventions, as the texts write them (two named families, no convention switch):

* **thesis** (:func:`gaussian`, LAWER / LWR):  w(x, y) = exp(−Δᵀ D Δ), D = diag of inverse
  squared bandwidths, *no* ½ factor (thesis Ch. 4 kernels of Eqs. 4.14–4.17, spec thesis_part1 §3.5).
* **grasping** (:func:`rbf`, the GP kernel):  k(x, y) = σ_a² exp(−½ Δᵀ W Δ), W = diag(1/ℓ²)
  (Kroemer et al. 2010 §2.2, spec grasping §2.2; σ_a = 0.75 there). The amplitude argument
  is the **variance** σ_a² (k(x, x) = σ_a²), as in scikit-learn's ``ConstantKernel`` and
  tinygp. The two are related by rbf(x, y, W, σ²) = σ² · gaussian(x, y, W / 2).

Products of a state and an action kernel (thesis Eq. 4.15, W = diag(w_i(s) w_i^a(a))):

  w(s, a; s_i, a_i) = exp(−Δ_sᵀ D Δ_s) · exp(−Δ_aᵀ D_A Δ_a)      (:func:`product`)

Query gradients (closed form; tests check them against ``jax.grad``):

  ∇_x exp(−Δᵀ D Δ)         = −2 S Δ · w              (S = D for a diagonal metric)
  ∇_x σ² exp(−½ Δᵀ W Δ)    = −S Δ · k                 (grasping §2.4: ∇k = −W(x − y) k)

Pairwise matrices (``*_matrix``) between X (N, d) and Y (M, d) never form the (N, M, d)
differences: with both sets shifted by a common offset c (the mean of Y, which reduces the
cancellation of the expansion and does not change any distance),

  q_M(x_n, y_m) = x̃_nᵀ S x̃_n + ỹ_mᵀ S ỹ_m − 2 x̃_nᵀ S ỹ_m,   x̃ = x − c,  clamped at ≥ 0,

one (N, d) × (d, M) matmul at ``Precision.HIGHEST`` (TF32 on a GPU would wreck the cancellation).
For a diagonal metric and d ≤ 2 (``DIRECT_MAX_DIM``) the sum Σ_k m_k (x_nk − y_mk)² of d
(N, M) planes is as cheap and exact, and is used instead.
The single-pair functions use the direct difference Δ. Chosen where the texts are silent:
the offset, the symmetrisation of a full metric, the clamp and the d ≤ 2 direct path.

Bad input (Python, at trace time): metric not of shape (d,) or (d, d), inputs of different
dimension → ``ValueError``; a concrete metric with a negative diagonal entry (or, full, not
symmetric positive semi-definite) → ``ValueError``. Traced metrics are not checked.

References: G. Neumann, PhD thesis (TU Graz 2012), Ch. 4 (LAWER, Eqs. 4.14–4.17); O. Kroemer, R. Detry,
J. Piater, J. Peters, "Combining active learning and reactive control for robot grasping",
RAS 58 (2010), §2.2 and §2.4; C. Rasmussen, C. Williams, *Gaussian Processes for Machine
Learning* (2006), §2.2 and §4.2.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

from mpjax._checks import concrete

__all__ = [
    "gaussian",
    "gaussian_grad",
    "gaussian_matrix",
    "product",
    "product_grad",
    "product_matrix",
    "rbf",
    "rbf_grad",
    "rbf_matrix",
    "sq_dist",
    "sq_dist_matrix",
]

_HIGHEST = jax.lax.Precision.HIGHEST
DIRECT_MAX_DIM = 2  # diagonal metrics up to this d: per-dimension differences instead of the expansion


# ---------------------------------------------------------------------------------------
# Validation


def check_metric(metric: ArrayLike, d: int, name: str = "metric") -> jax.Array:
    """Validate a (d,) diagonal or (d, d) full metric and return it as an array.

    Args:
      metric: (d,) diagonal entries or (d, d) matrix.
      d: input dimension.
      name: argument name used in error messages.

    Returns:
      ``jnp.asarray(metric)``.
    """
    metric = jnp.asarray(metric)
    if metric.shape not in ((d,), (d, d)):
        raise ValueError(
            f"{name} has shape {metric.shape}; allowed: ({d},) for a diagonal metric or ({d}, {d}) for a full one"
        )
    value = concrete(metric)
    if value is not None:
        if value.ndim == 1 and np.any(value < 0):
            raise ValueError(f"{name}={value!r} has negative entries; a diagonal metric must be ≥ 0")
        if value.ndim == 2:
            sym = 0.5 * (value + value.T)
            tol = 1e-6 * max(float(np.max(np.abs(value))), 1e-30)
            if np.max(np.abs(value - value.T)) > tol or np.min(np.linalg.eigvalsh(sym.astype(np.float64))) < -tol:
                raise ValueError(f"{name}={value!r} must be a symmetric positive semi-definite (d, d) matrix")
    return metric


def _check_vectors(x: ArrayLike, y: ArrayLike, names: tuple[str, str] = ("x", "y")) -> tuple[jax.Array, jax.Array]:
    x, y = jnp.asarray(x), jnp.asarray(y)
    if x.ndim != 1 or y.ndim != 1 or x.shape != y.shape:
        raise ValueError(f"{names[0]} and {names[1]} have shapes {x.shape} and {y.shape}; both must be (d,) with one d")
    return x, y


def _check_sets(x: ArrayLike, y: ArrayLike, names: tuple[str, str] = ("X", "Y")) -> tuple[jax.Array, jax.Array]:
    x, y = jnp.asarray(x), jnp.asarray(y)
    if x.ndim != 2 or y.ndim != 2 or x.shape[1] != y.shape[1]:
        raise ValueError(
            f"{names[0]} and {names[1]} have shapes {x.shape} and {y.shape}; allowed: (N, d) and (M, d) with one d"
        )
    return x, y


def _sym(metric: jax.Array) -> jax.Array:
    return metric if metric.ndim == 1 else 0.5 * (metric + metric.T)


def _apply(metric: jax.Array, v: jax.Array) -> jax.Array:
    """S v for the (symmetrised) metric; v (..., d)."""
    if metric.ndim == 1:
        return v * metric.reshape((1,) * (v.ndim - 1) + metric.shape)
    return jnp.matmul(v, _sym(metric), precision=_HIGHEST)  # S symmetric: v S = (S v)ᵀ


# ---------------------------------------------------------------------------------------
# Distances


def sq_dist(x: ArrayLike, y: ArrayLike, metric: ArrayLike) -> jax.Array:
    """Squared Mahalanobis distance q_M(x, y) = (x − y)ᵀ M (x − y).

    Args:
      x, y: (d,) inputs.
      metric: (d,) diagonal or (d, d) full metric M.

    Returns:
      () the distance, from the direct difference.
    """
    x, y = _check_vectors(x, y)
    metric = check_metric(metric, x.shape[0])
    delta = x - y
    return jnp.sum(delta * _apply(metric, delta))


def sq_dist_matrix(X: ArrayLike, Y: ArrayLike, metric: ArrayLike) -> jax.Array:
    """Pairwise squared Mahalanobis distances, by the norm expansion (module docstring).

    Args:
      X: (N, d) first set.
      Y: (M, d) second set.
      metric: (d,) diagonal or (d, d) full metric M.

    Returns:
      (N, M) distances q_M(X_n, Y_m) ≥ 0, without forming (N, M, d) differences.
    """
    X, Y = _check_sets(X, Y)
    metric = check_metric(metric, X.shape[1])
    if metric.ndim == 1 and X.shape[1] <= DIRECT_MAX_DIM:
        # Few dimensions: Σ_k m_k (x_k − y_k)² over (N, M) planes, one fused loop, exact.
        q = jnp.zeros((X.shape[0], Y.shape[0]), jnp.result_type(X, Y, metric))
        for k in range(X.shape[1]):
            q = q + metric[k] * jnp.square(X[:, k][:, None] - Y[:, k][None, :])
        return q
    # Any common offset leaves distances unchanged; the mean of Y keeps the expansion's
    # terms small (less cancellation). Its gradient contribution is exactly zero.
    offset = jax.lax.stop_gradient(jnp.mean(Y, axis=0, keepdims=True))
    Xc, Yc = X - offset, Y - offset
    XS = _apply(metric, Xc)  # (N, d)
    xx = jnp.sum(XS * Xc, axis=1)  # (N,)
    yy = jnp.sum(_apply(metric, Yc) * Yc, axis=1)  # (M,)
    cross = jnp.matmul(XS, Yc.T, precision=_HIGHEST)  # (N, M)
    return jnp.maximum(xx[:, None] + yy[None, :] - 2.0 * cross, 0.0)


# ---------------------------------------------------------------------------------------
# Thesis convention: exp(−Δᵀ D Δ)


def gaussian(x: ArrayLike, y: ArrayLike, metric: ArrayLike) -> jax.Array:
    """Thesis-convention Gaussian kernel w(x, y) = exp(−(x − y)ᵀ D (x − y)) (thesis Ch. 4, LAWER).

    Args:
      x: (d,) query.
      y: (d,) centre (data point).
      metric: (d,) diagonal or (d, d) full metric D (no ½ factor).

    Returns:
      () the weight in (0, 1].
    """
    return jnp.exp(-sq_dist(x, y, metric))


def gaussian_grad(x: ArrayLike, y: ArrayLike, metric: ArrayLike) -> jax.Array:
    """Gradient of :func:`gaussian` with respect to the query x: −2 S (x − y) w(x, y).

    Args:
      x: (d,) query.
      y: (d,) centre.
      metric: (d,) diagonal or (d, d) full metric D.

    Returns:
      (d,) ∂w/∂x.
    """
    x, y = _check_vectors(x, y)
    metric = check_metric(metric, x.shape[0])
    delta = x - y
    s_delta = _apply(metric, delta)
    return -2.0 * s_delta * jnp.exp(-jnp.sum(delta * s_delta))


def gaussian_matrix(X: ArrayLike, Y: ArrayLike, metric: ArrayLike) -> jax.Array:
    """Pairwise thesis-convention kernel matrix exp(−q_D(X_n, Y_m)).

    Args:
      X: (N, d) queries.
      Y: (M, d) centres.
      metric: (d,) diagonal or (d, d) full metric D.

    Returns:
      (N, M) weights.
    """
    return jnp.exp(-sq_dist_matrix(X, Y, metric))


# ---------------------------------------------------------------------------------------
# Grasping-paper convention: σ² exp(−½ Δᵀ W Δ)


def rbf(x: ArrayLike, y: ArrayLike, metric: ArrayLike, variance: jax.Array | float = 1.0) -> jax.Array:
    """Grasping-paper kernel k(x, y) = σ_a² exp(−½ (x − y)ᵀ W (x − y)) (grasping §2.2).

    Args:
      x: (d,) query.
      y: (d,) data point.
      metric: (d,) diagonal W = 1/ℓ² or (d, d) full W.
      variance: () σ_a², the kernel's value at x = y.

    Returns:
      () the covariance.
    """
    return variance * jnp.exp(-0.5 * sq_dist(x, y, metric))


def rbf_grad(x: ArrayLike, y: ArrayLike, metric: ArrayLike, variance: jax.Array | float = 1.0) -> jax.Array:
    """Gradient of :func:`rbf` with respect to the query: −W (x − y) k(x, y) (grasping §2.4).

    Args:
      x: (d,) query.
      y: (d,) data point.
      metric: (d,) diagonal or (d, d) full metric W.
      variance: () σ_a².

    Returns:
      (d,) ∂k/∂x.
    """
    x, y = _check_vectors(x, y)
    metric = check_metric(metric, x.shape[0])
    delta = x - y
    s_delta = _apply(metric, delta)
    return -s_delta * (variance * jnp.exp(-0.5 * jnp.sum(delta * s_delta)))


def rbf_matrix(X: ArrayLike, Y: ArrayLike, metric: ArrayLike, variance: jax.Array | float = 1.0) -> jax.Array:
    """Pairwise grasping-convention kernel matrix σ² exp(−½ q_W(X_n, Y_m)).

    Args:
      X: (N, d) first set.
      Y: (M, d) second set.
      metric: (d,) diagonal or (d, d) full metric W.
      variance: () σ_a².

    Returns:
      (N, M) covariances.
    """
    return variance * jnp.exp(-0.5 * sq_dist_matrix(X, Y, metric))


# ---------------------------------------------------------------------------------------
# Products of a state kernel and an action kernel (thesis convention)


def product(
    s: ArrayLike, s_i: ArrayLike, a: ArrayLike, a_i: ArrayLike, state_metric: ArrayLike, action_metric: ArrayLike
) -> jax.Array:
    """State × action kernel w(s, s_i) w^a(a, a_i) = exp(−Δ_sᵀ D Δ_s − Δ_aᵀ D_A Δ_a) (thesis Eq. 4.15).

    For the grasping convention use ``rbf(s, s_i, W_s, σ²) * rbf(a, a_i, W_a)``.

    Args:
      s: (d_s,) query state; s_i: (d_s,) data state.
      a: (d_a,) query action; a_i: (d_a,) data action.
      state_metric: (d_s,) or (d_s, d_s) D.
      action_metric: (d_a,) or (d_a, d_a) D_A.

    Returns:
      () the weight.
    """
    return jnp.exp(-sq_dist(s, s_i, state_metric) - sq_dist(a, a_i, action_metric))


def product_grad(
    s: ArrayLike, s_i: ArrayLike, a: ArrayLike, a_i: ArrayLike, state_metric: ArrayLike, action_metric: ArrayLike
) -> tuple[jax.Array, jax.Array]:
    """Gradient of :func:`product` with respect to the query (s, a).

    Args:
      s, s_i, a, a_i, state_metric, action_metric: as in :func:`product`.

    Returns:
      ((d_s,), (d_a,)) ∂w/∂s = −2 S_D Δ_s w and ∂w/∂a = −2 S_{D_A} Δ_a w.
    """
    s, s_i = _check_vectors(s, s_i, ("s", "s_i"))
    a, a_i = _check_vectors(a, a_i, ("a", "a_i"))
    state_metric = check_metric(state_metric, s.shape[0], "state_metric")
    action_metric = check_metric(action_metric, a.shape[0], "action_metric")
    ds, da = s - s_i, a - a_i
    sds, sda = _apply(state_metric, ds), _apply(action_metric, da)
    w = jnp.exp(-jnp.sum(ds * sds) - jnp.sum(da * sda))
    return -2.0 * sds * w, -2.0 * sda * w


def product_matrix(
    S: ArrayLike, A: ArrayLike, S2: ArrayLike, A2: ArrayLike, state_metric: ArrayLike, action_metric: ArrayLike
) -> jax.Array:
    """Pairwise state × action kernel matrix between (S, A) and (S2, A2).

    Args:
      S: (N, d_s) query states; A: (N, d_a) query actions.
      S2: (M, d_s) data states; A2: (M, d_a) data actions.
      state_metric: (d_s,) or (d_s, d_s) D.
      action_metric: (d_a,) or (d_a, d_a) D_A.

    Returns:
      (N, M) weights exp(−q_D(S_n, S2_m) − q_{D_A}(A_n, A2_m)).
    """
    S, S2 = _check_sets(S, S2, ("S", "S2"))
    A, A2 = _check_sets(A, A2, ("A", "A2"))
    if S.shape[0] != A.shape[0] or S2.shape[0] != A2.shape[0]:
        raise ValueError(
            f"S {S.shape} / A {A.shape} and S2 {S2.shape} / A2 {A2.shape}: states and actions must pair up row by row"
        )
    dist = sq_dist_matrix(S, S2, state_metric) + sq_dist_matrix(A, A2, action_metric)
    return jnp.exp(-dist)
