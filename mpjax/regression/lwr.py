"""Memory-based locally weighted (linear) regression (LWR), chunked, with local Jacobians and a FIFO buffer.

Notation (one data set; N samples, M queries, d inputs, k outputs):

  x_i ∈ ℝ^d, y_i ∈ ℝ^k   data, i = 1 … N  (X: N×d, Y: N×k)
  u_i ≥ 0                per-sample weight (LAWER's advantage weight u_i = exp(τĀ(s_i, a_i)); 1 if absent)
  q ∈ ℝ^d                a query
  D                      metric: diagonal (d,) or full symmetric positive definite (d, d)
  w_i(q)                 u_i exp(−(x_i − q)ᵀ D (x_i − q))        (thesis Ch. 4 state kernel, no ½ factor)
  e                      expansion point of the local model: e = q (``centering="query"``) or e = 0
                         (``"origin"``, the thesis' literal s̃ = [1, sᵀ]ᵀ)
  z_i                    [1, (x_i − e)ᵀ]ᵀ ∈ ℝ^{d+1}   (local linear model with offset)
  W(q)                   diag(w_1(q), …, w_N(q))
  λ ≥ 0                  ridge constant (the thesis' σ)

Local linear model (thesis Eqs. 4.15/4.16 with the ridge of the Ch. 4 footnote; Atkeson et al. 1997):

  β(q) = (ZᵀW(q)Z + λI)⁻¹ ZᵀW(q)Y ∈ ℝ^{(d+1)×k},    ŷ(q) = β₀ + (q − e)ᵀ β_x,

i.e. β minimises Σ_i w_i(q) ‖y_i − βᵀz_i‖² + λ‖β‖²_F (λ also penalises the offset, as the
footnote's σI). Local constant model (Nadaraya–Watson, used for LAWER's local advantage
statistics, Eq. 4.14): ŷ(q) = Σ_i w_i y_i / (Σ_i w_i + λ), the same problem with z_i = [1].

Jacobians. :func:`fit` returns the **slope of the local model**, J(q) = β_xᵀ ∈ ℝ^{k×d} (the
usual "LWR Jacobian", what AICO's linearisation (thesis Eq. 8.12) takes from the local linear
fit; zero for the local constant model). It is *not* the derivative of the prediction: the
weights w_i(q) depend on q too, and the full derivative dŷ/dq = J(q) + Σ_i (∂ŷ/∂w_i)(∂w_i/∂q)
(exact for λ = 0, where the fitted affine function does not depend on e; with λ > 0 and e = q a
term of order λ adds to it) is what :func:`full_jacobian` returns (forward-mode AD through the
chunked computation). The
two agree where the data are locally linear or the kernel is wide compared with the curvature
of the data; for a noisy or curved target the slope is the smoother, better-behaved
linearisation, the full derivative the exact one of the prediction surface.

Chunking (the scale rule of issue 6: 1e5 data × 1e5 queries on a 24 GB CPU). Queries are
processed in chunks of ``query_chunk`` (``lax.map``), data in chunks of ``data_chunk``
(``lax.scan``); per pair of chunks the kernel block W (query_chunk × data_chunk) is formed and
the moments ZᵀWZ (upper triangle) and ZᵀWY are accumulated with one matrix product
W · F, F_i = [z_i ⊗ z_i (upper triangle), z_i ⊗ y_i]. Nothing of size N × M exists. Per query the
(d+1)×(d+1) normal equations are solved by an unrolled, batch-vectorised Cholesky
factorisation (:func:`mpjax._linalg.spd_solve_batched`).

Choices where the texts are silent (**chosen**):

* Expansion point e = q (``centering="query"``): the fit is then translation invariant and
  ŷ = β₀; ``"origin"`` reproduces the thesis' uncentred s̃ = [1, sᵀ]ᵀ, for which the ridge term
  shrinks the offset at the origin instead of the prediction. Without ridge both give the
  same prediction and slope.
* Default ridge λ = 1e-6 (absolute, in the units of Σ w_i; the thesis gives no value) and
  metric D = I. A query far from all data (Σw → 0) then predicts 0 with zero slope instead of
  NaN — also one so far that |q − c|²_D overflows (|q| ≳ 1e19 in float32: its weights are set
  to 0), and a sample that far contributes nothing; with λ = 0 a locally rank-deficient
  design gives NaN for that query only.
* Samples with u_i = 0, a negative or non-finite u_i, or a non-finite x_i or y_i contribute
  nothing (masked before any arithmetic, so NaN in an empty slot cannot poison a result).
* Moments are accumulated per block (query chunk × data chunk) about a block expansion point
  c, the mean of the block's queries or of its valid data, whichever set is more compact
  (smaller mean squared D-distance to its mean), and shifted exactly to each query's own
  expansion point before they are summed (z' = T z, T = [[1, 0], [c − e, I]]). Squared
  distances use |q−c|²_D + |x−c|²_D − 2(q−c)ᵀD(x−c) (a matrix product). In float32 the
  rounding of a block grows like 1e-7 · |q − c|²_D for the pairs that matter, so it is smallest
  when the queries or the data come in spatially coherent order (a trajectory, a buffer filled
  by roll-outs). Measured against float64 (1e4 points in 2-D, range/bandwidth = 100, random
  order): median error 6e-7 in the value, 2e-5 in the slope; worst 7e-5 and 1e-3 at queries
  near the edge of the data, where the local fit extrapolates and is ill-conditioned. Use
  float64 for ill-conditioned local fits.
* Chunk sizes 1024 queries × 1024 data (both capped at M and N): kernel blocks of 4 MiB in
  float32, the size of a core's L2 cache; blocks of about 1M entries (1024×1024, 2048×512,
  4096×256) measured fastest on a shared 2-core AVX-512 CPU (≈ 0.7–1.2 ns per query–sample
  pair for d = 2, 1.5–3 ns for d = 8, the matrix product W · F dominating), 4× larger blocks
  30–40 % slower. Peak temporary memory of a 1e5 × 1e5 fit: ≈ 11 MiB (XLA memory analysis).
* FIFO buffer (thesis §8.4, 1e5 samples): a ring of fixed capacity with a write pointer and a
  count; empty slots have weight 0 and are ignored by the masking above, so the fit on a
  buffer equals the fit on the samples it holds, with the same compiled code as it fills.

References: G. Neumann, PhD thesis (TU Graz 2012), Ch. 4 (Eqs. 4.14–4.17 and footnote) and
§8.4; C. G. Atkeson, A. W. Moore, S. Schaal, "Locally weighted learning", AI Review 11 (1997).
"""

from __future__ import annotations

import math
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jax.typing import ArrayLike, DTypeLike

from mpjax._checks import check_choice, check_float, check_int, check_nonnegative, concrete, real_array
from mpjax._linalg import BATCHED_UNROLL_MAX, map_chunks, spd_solve_batched
from mpjax._struct import config_dataclass, pytree_dataclass

MODELS = ("linear", "constant")
CENTERINGS = ("query", "origin")
UNROLL_MAX = BATCHED_UNROLL_MAX  # largest d + 1 solved by the unrolled Cholesky; larger systems use LAPACK
_HIGHEST = lax.Precision.HIGHEST


@config_dataclass
class Config:
    """Static description of an LWR model.

    Attributes:
      n_inputs: d, dimension of the inputs x and the queries q.
      model: ``"linear"`` (local linear model with offset) or ``"constant"`` (Nadaraya–Watson).
      centering: ``"query"`` (expand the local model at the query) or ``"origin"`` (module docstring).
      query_chunk: queries per chunk (capped at the number of queries).
      data_chunk: data samples per chunk (capped at the number of samples).
    """

    n_inputs: int
    model: str = "linear"
    centering: str = "query"
    query_chunk: int = 1024
    data_chunk: int = 1024

    def __post_init__(self) -> None:
        for name in ("n_inputs", "query_chunk", "data_chunk"):
            check_int(f"lwr.Config.{name}", getattr(self, name), 1)
        for name, allowed in (("model", MODELS), ("centering", CENTERINGS)):
            check_choice(f"lwr.Config.{name}", getattr(self, name), allowed)


@pytree_dataclass
class Params:
    """What one may sweep, vmap or differentiate.

    Attributes:
      metric: D, (d,) diagonal (inverse squared bandwidths) or (d, d) symmetric positive definite.
      ridge: () ridge constant λ ≥ 0.
    """

    metric: jax.Array
    ridge: jax.Array


@pytree_dataclass
class LocalFit:
    """The local models at a batch of queries (without the M axis for a single query).

    Attributes:
      value: (M, k) prediction ŷ(q) ((M,) for one-dimensional targets).
      jacobian: (M, k, d) slope of the local linear model J = β_xᵀ ((M, d) for one-dimensional
        targets); zeros for ``model="constant"``.
      weight_sum: (M,) Σ_i w_i(q), the kernel mass behind each prediction.
    """

    value: jax.Array
    jacobian: jax.Array
    weight_sum: jax.Array


@pytree_dataclass
class Buffer:
    """Fixed-capacity FIFO data set (capacity C = ``x.shape[0]``).

    Attributes:
      x: (C, d) inputs; y: (C, k) targets; weight: (C,) per-sample weights (0 in empty slots).
      pointer: () int32, the slot the next sample is written to (the oldest once full).
      count: () int32, number of filled slots (≤ C).
    """

    x: jax.Array
    y: jax.Array
    weight: jax.Array
    pointer: jax.Array
    count: jax.Array


# ---------------------------------------------------------------------------------------------
# Parameters and validation


def default_params(
    config: Config, *, bandwidth: float = 1.0, ridge: float = 1e-6, dtype: DTypeLike = jnp.float32
) -> Params:
    """Isotropic diagonal metric D = I / bandwidth² and ridge λ (module docstring)."""
    check_float("bandwidth", bandwidth, 0.0)
    return make_params(config, jnp.full((config.n_inputs,), 1.0 / bandwidth**2, dtype), ridge)


def make_params(config: Config, metric: ArrayLike, ridge: ArrayLike = 1e-6) -> Params:
    """Build validated :class:`Params`; a scalar metric means D = metric · I (diagonal).

    Raises:
      ValueError: a metric of the wrong shape, not positive (definite), or a negative ridge.
    """
    metric = jnp.asarray(metric)
    dtype = metric.dtype if jnp.issubdtype(metric.dtype, jnp.floating) else jnp.float32
    metric = metric.astype(dtype)
    if metric.ndim == 0:
        metric = jnp.full((config.n_inputs,), metric, dtype)
    params = Params(metric=metric, ridge=jnp.asarray(ridge, dtype))
    check_params(config, params)
    return params


def check_params(config: Config, params: Params) -> None:
    """Raise ``ValueError`` for a metric or ridge that does not fit ``config`` (values when concrete)."""
    d = config.n_inputs
    shape = tuple(np.shape(params.metric))
    if shape not in ((d,), (d, d)):
        raise ValueError(
            f"lwr.Params.metric has shape {shape}; expected ({d},) (diagonal) or ({d}, {d}) for n_inputs={d}"
        )
    if np.shape(params.ridge) != ():
        raise ValueError(f"lwr.Params.ridge has shape {np.shape(params.ridge)}; expected () (a scalar)")
    metric = concrete(params.metric)
    if metric is not None:
        if not np.all(np.isfinite(metric)):
            raise ValueError(f"lwr.Params.metric={metric!r} must be finite")
        if metric.ndim == 1 and np.any(metric <= 0):
            raise ValueError(f"lwr.Params.metric={metric!r} must be positive (inverse squared bandwidths)")
        if metric.ndim == 2:
            m = metric.astype(np.float64)
            if not np.allclose(m, m.T, rtol=1e-5, atol=1e-8 * np.max(np.abs(m))):
                raise ValueError(f"lwr.Params.metric={metric!r} must be symmetric")
            if np.linalg.eigvalsh(m).min() <= 0:
                raise ValueError(f"lwr.Params.metric={metric!r} must be positive definite")
    check_nonnegative("lwr.Params.ridge", params.ridge)


def _check_weights(name: str, weights: ArrayLike, n: int) -> None:
    if np.shape(weights) != (n,):
        raise ValueError(f"{name} has shape {np.shape(weights)}; expected ({n},), one weight per sample")
    value = concrete(weights)
    if value is not None and np.any(value < 0):
        raise ValueError(f"{name} has negative entries (min {np.nanmin(value)!r}); weights must be ≥ 0")


def _check_data(
    config: Config, params: Params, x: ArrayLike, y: ArrayLike, queries: ArrayLike, weights: ArrayLike | None
) -> None:
    check_params(config, params)
    for name, value in (("x", x), ("y", y), ("queries", queries)):
        real_array(name, value)
    if weights is not None:
        real_array("weights", weights)
    d = config.n_inputs
    xs, ys, qs = np.shape(x), np.shape(y), np.shape(queries)
    if len(xs) != 2 or xs[1] != d:
        raise ValueError(f"x has shape {xs}; expected (N, {d}) for n_inputs={d}")
    if xs[0] < 1:
        raise ValueError(f"x has shape {xs}; at least one sample is needed")
    if len(ys) not in (1, 2) or ys[0] != xs[0]:
        raise ValueError(f"y has shape {ys}; expected ({xs[0]},) or ({xs[0]}, k), one row per sample of x")
    if len(qs) not in (1, 2) or qs[-1] != d or (len(qs) == 2 and qs[0] < 1):
        raise ValueError(f"queries has shape {qs}; expected (M, {d}) or ({d},) to match x of shape {xs}")
    if weights is not None:
        _check_weights("weights", weights, xs[0])


# ---------------------------------------------------------------------------------------------
# Core


def _metric_apply(metric: jax.Array, v: jax.Array) -> jax.Array:
    """v D for rows v: (..., d) → (..., d)."""
    if metric.ndim == 1:
        return v * metric.reshape((1,) * (v.ndim - 1) + metric.shape)
    return jnp.matmul(v, metric, precision=_HIGHEST)


def _centre_spread(points: jax.Array, mask: jax.Array, metric: jax.Array):
    """Mean of the masked rows of points (..., n, d) and their mean squared D-distance to it."""
    m = mask.astype(points.dtype)[..., None]
    count = jnp.maximum(jnp.sum(m, axis=-2), 1.0)  # (..., 1)
    centre = jnp.sum(jnp.where(m > 0, points, 0.0), axis=-2) / count  # (..., d)
    delta = jnp.where(m > 0, points - centre[..., None, :], 0.0)
    spread = jnp.sum(_metric_apply(metric, delta) * delta, axis=(-2, -1)) / count[..., 0]
    return lax.stop_gradient(centre), lax.stop_gradient(spread)


def shift_moments(a: jax.Array, b: jax.Array, s: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Moments about c → moments about e for z' = T z, T = [[1, 0], [s, I]], s = c − e (per query).

    The normal-equation moments of the local linear model with design z = [1, (x − c)ᵀ]ᵀ,
    re-expanded exactly at another point e (the moments' first row/column is the offset's).

    Args:
      a: (Mq, n, n) Σ_i w_i z_i z_iᵀ, n = d + 1.
      b: (Mq, n, k) Σ_i w_i z_i y_iᵀ.
      s: (Mq, d) c − e per query.

    Returns:
      (a', b') = (T a Tᵀ, T b) with the shapes of (a, b).
    """
    a00, ax0, axx = a[:, 0, 0], a[:, 1:, 0], a[:, 1:, 1:]
    ax0_new = ax0 + s * a00[:, None]
    axx_new = axx + s[:, :, None] * ax0[:, None, :] + ax0_new[:, :, None] * s[:, None, :]
    top = jnp.concatenate([a00[:, None], ax0_new], axis=1)  # (Mq, n): first row = first column
    a = jnp.concatenate([top[:, None, :], jnp.concatenate([ax0_new[:, :, None], axx_new], axis=2)], axis=1)
    b = jnp.concatenate([b[:, :1, :], b[:, 1:, :] + s[:, :, None] * b[:, :1, :]], axis=1)
    return a, b


def _fit_chunk(config: Config, params: Params, data, queries: jax.Array):
    """Local models for one chunk of queries, scanning over the data chunks.

    Args:
      data: (x, y, u, centre, spread) with shapes (B, Nc, d), (B, Nc, k), (B, Nc), (B, d), (B,):
        sanitised data in B chunks with the mean and mean squared D-distance of each chunk's
        valid samples.
      queries: (Mq, d).

    Returns:
      (value (Mq, k), jacobian (Mq, k, d), weight_sum (Mq,)).
    """
    xs, ys = data[0], data[1]
    d, k = xs.shape[-1], ys.shape[-1]
    mq = queries.shape[0]
    dtype = xs.dtype
    linear = config.model == "linear"
    n = d + 1 if linear else 1
    iu, ju = np.triu_indices(n)
    index = np.zeros((n, n), np.int64)
    index[iu, ju] = index[ju, iu] = np.arange(len(iu))
    q_usable = jnp.all(jnp.isfinite(queries), axis=-1) & _in_range(queries, params.metric)
    q_centre, q_spread = _centre_spread(queries, q_usable, params.metric)
    expansion = queries if config.centering == "query" else jnp.zeros_like(queries)

    def body(carry, chunk):
        x, y, u, x_centre, x_spread = chunk
        # Expansion point of this block: the centre of the more compact of its two point sets
        # (module docstring), so that float32 cancellation stays small where weights matter.
        c = jnp.where(q_spread <= x_spread, q_centre, x_centre)  # (d,)
        qc, xc = queries - c[None, :], x - c[None, :]
        qd = _metric_apply(params.metric, qc)
        qq = jnp.sum(qd * qc, axis=-1)  # (Mq,) |q − c|²_D
        xx = jnp.sum(_metric_apply(params.metric, xc) * xc, axis=-1)  # (Nc,)
        # a query or sample whose |· − c|²_D overflows (|q| ~ 1e19 and beyond) is beyond every
        # kernel's reach: its weights are 0 and its moments are not formed (inf − inf and
        # 0 · inf in them made such a query's prediction NaN)
        q_far, x_far = ~jnp.isfinite(qq), ~jnp.isfinite(xx)
        cross = jnp.matmul(qd, jnp.where(x_far[:, None], 0.0, xc).T, precision=_HIGHEST)  # (Mq, Nc)
        sq = jnp.maximum(qq[:, None] + xx[None, :] - 2.0 * cross, 0.0)
        w = u[None, :] * jnp.exp(-sq)  # (Mq, Nc) thesis Ch. 4 kernel w_i(q) times u_i (Eq. 4.16)
        w = jnp.where(q_far[:, None] | x_far[None, :], 0.0, w)
        z = jnp.concatenate([jnp.ones((x.shape[0], 1), dtype), xc], axis=-1)[:, :n]  # (Nc, n)
        feats = jnp.concatenate(
            [z[:, iu] * z[:, ju], (z[:, :, None] * y[:, None, :]).reshape(x.shape[0], n * k)], axis=-1
        )
        feats = jnp.where(x_far[:, None], 0.0, feats)
        acc = jnp.matmul(w, feats, precision=_HIGHEST)  # (Mq, P) moments about c
        a, b = acc[:, index], acc[:, len(iu) :].reshape(mq, n, k)
        if linear:
            a, b = shift_moments(a, b, jnp.where(q_far[:, None], 0.0, c[None, :] - expansion))
        return (carry[0] + a, carry[1] + b), None

    init = (jnp.zeros((mq, n, n), dtype), jnp.zeros((mq, n, k), dtype))
    (a, b), _ = lax.scan(body, init, data)
    weight_sum = a[:, 0, 0]
    if not linear:
        value = b[:, 0, :] / (weight_sum + params.ridge)[:, None]  # Nadaraya–Watson with ridge
        return value, jnp.zeros((mq, k, d), dtype), weight_sum
    eye = jnp.eye(n, dtype=dtype)
    # thesis Eq. 4.16 with the ridge footnote
    beta = spd_solve_batched(a + params.ridge * eye[None, :, :], b, UNROLL_MAX)
    offset = queries - expansion  # zero for centering="query"
    value = beta[:, 0, :] + jnp.einsum("md,mdk->mk", offset, beta[:, 1:, :], precision=_HIGHEST)
    return value, jnp.swapaxes(beta[:, 1:, :], 1, 2), weight_sum


def _in_range(points: jax.Array, metric: jax.Array) -> jax.Array:
    """(...,) bool: |p|²_D is finite (beyond |p|_D ≈ 1e19 in float32 no distance can be formed)."""
    return jnp.isfinite(jnp.sum(_metric_apply(metric, points) * points, axis=-1))


def _sanitise(x, y, weights, dtype, metric):
    """Mask unusable samples (weight ≤ 0, non-finite anything, or out of range) to x = y = u = 0."""
    u = jnp.ones((x.shape[0],), dtype) if weights is None else jnp.asarray(weights, dtype)
    valid = jnp.isfinite(u) & (u > 0) & jnp.all(jnp.isfinite(x), axis=-1) & jnp.all(jnp.isfinite(y), axis=-1)  # (N,)
    valid = valid & _in_range(jnp.where(valid[:, None], x, 0.0), metric)
    x = jnp.where(valid[:, None], x, 0.0)
    y = jnp.where(valid[:, None], y, 0.0)
    return x, y, jnp.where(valid, u, 0.0)


def _prepare(config, params, x, y, queries, weights):
    """Cast to one float dtype, add the k and M axes, mask unusable samples, cut data into chunks."""
    dtype = jnp.result_type(x, y, queries, params.metric, params.ridge)
    if not jnp.issubdtype(dtype, jnp.floating):
        dtype = jnp.float32
    x, y, queries = (jnp.asarray(v, dtype) for v in (x, y, queries))
    params = Params(metric=jnp.asarray(params.metric, dtype), ridge=jnp.asarray(params.ridge, dtype))
    y = y[:, None] if y.ndim == 1 else y
    queries = queries[None, :] if queries.ndim == 1 else queries
    x, y, u = _sanitise(x, y, weights, dtype, params.metric)
    n = x.shape[0]
    nc = min(config.data_chunk, n)
    blocks = math.ceil(n / nc)
    pad = blocks * nc - n
    xs = jnp.pad(x, ((0, pad), (0, 0))).reshape(blocks, nc, x.shape[1])
    us = jnp.pad(u, (0, pad)).reshape(blocks, nc)
    centre, spread = _centre_spread(xs, us > 0, params.metric)
    data = (xs, jnp.pad(y, ((0, pad), (0, 0))).reshape(blocks, nc, y.shape[1]), us, centre, spread)
    return params, data, queries


@partial(jax.jit, static_argnums=(0, 6))
def _compute(config: Config, params: Params, x, y, queries, weights, what: str):
    """The jitted body of :func:`fit` (``what="fit"``) and :func:`full_jacobian` (``"full"``)."""
    vector_y, single = np.ndim(y) == 1, np.ndim(queries) == 1
    params, data, queries = _prepare(config, params, x, y, queries, weights)
    if what == "fit":
        out = LocalFit(*map_chunks(lambda q: _fit_chunk(config, params, data, q), queries, config.query_chunk))
        if vector_y:
            out = LocalFit(value=out.value[:, 0], jacobian=out.jacobian[:, 0, :], weight_sum=out.weight_sum)
    else:
        d = queries.shape[1]

        def chunk(q):
            def value(delta):  # every prediction depends on its own query only: one tangent per input
                return _fit_chunk(config, params, data, q + delta[None, :])[0]

            return jax.jacfwd(value)(jnp.zeros((d,), q.dtype))  # (Mq, k, d)

        out = map_chunks(chunk, queries, config.query_chunk)
        out = out[:, 0, :] if vector_y else out
    return jax.tree.map(lambda v: v[0], out) if single else out


def fit(
    config: Config,
    params: Params,
    x: ArrayLike,
    y: ArrayLike,
    queries: ArrayLike,
    weights: ArrayLike | None = None,
) -> LocalFit:
    """Local models at a batch of queries: prediction, local-model slope and kernel mass.

    Memory is O(query_chunk × data_chunk + N (d + k) + M (d + 1) k); no N × M array is formed.
    Jitted internally (``config`` static); callable inside ``jit``/``vmap``.

    Args:
      config: static configuration (``n_inputs`` = d).
      params: metric D and ridge λ.
      x: (N, d) inputs.
      y: (N, k) or (N,) targets.
      queries: (M, d) queries, or (d,) for one.
      weights: optional (N,) per-sample weights u_i ≥ 0 multiplying the kernel weights.

    Returns:
      :class:`LocalFit` with value (M, k), jacobian (M, k, d) (the slope β_xᵀ, see the module
      docstring) and weight_sum (M,); the k axis is dropped for (N,) targets, the M axis for a
      (d,) query.

    Raises:
      ValueError: shapes that do not match ``config`` or each other, a bad metric or ridge,
        negative (concrete) weights.
    """
    _check_data(config, params, x, y, queries, weights)
    return _compute(config, params, x, y, queries, weights, "fit")


def predict(
    config: Config,
    params: Params,
    x: ArrayLike,
    y: ArrayLike,
    queries: ArrayLike,
    weights: ArrayLike | None = None,
) -> jax.Array:
    """Predictions ŷ(q): (M, k) (or (M,), (k,), () — see :func:`fit`)."""
    return fit(config, params, x, y, queries, weights).value


def jacobian(
    config: Config,
    params: Params,
    x: ArrayLike,
    y: ArrayLike,
    queries: ArrayLike,
    weights: ArrayLike | None = None,
) -> jax.Array:
    """Slope of the local linear model at each query, J = β_xᵀ: (M, k, d) (see :func:`fit`)."""
    return fit(config, params, x, y, queries, weights).jacobian


def full_jacobian(
    config: Config,
    params: Params,
    x: ArrayLike,
    y: ArrayLike,
    queries: ArrayLike,
    weights: ArrayLike | None = None,
) -> jax.Array:
    """Full derivative of the prediction dŷ/dq, including the dependence of w_i(q) on q.

    Forward-mode AD through the chunked fit: one shared tangent direction per input
    dimension for a whole query chunk (each prediction depends on its own query only), so the
    cost is about (d + 1) × :func:`predict` and the memory (d + 1) × its kernel block.

    Args / Raises: as :func:`fit`.

    Returns:
      (M, k, d) (k dropped for (N,) targets, M for a (d,) query).
    """
    _check_data(config, params, x, y, queries, weights)
    return _compute(config, params, x, y, queries, weights, "full")


# ---------------------------------------------------------------------------------------------
# FIFO data buffer (thesis §8.4)


def init_buffer(capacity: int, n_inputs: int, n_outputs: int, dtype: DTypeLike = jnp.float32) -> Buffer:
    """An empty FIFO buffer of ``capacity`` samples (x: (C, d), y: (C, k), all weights 0)."""
    for name, value in (("capacity", capacity), ("n_inputs", n_inputs), ("n_outputs", n_outputs)):
        check_int(name, value, 1)
    return Buffer(
        x=jnp.zeros((capacity, n_inputs), dtype),
        y=jnp.zeros((capacity, n_outputs), dtype),
        weight=jnp.zeros((capacity,), dtype),
        pointer=jnp.zeros((), jnp.int32),
        count=jnp.zeros((), jnp.int32),
    )


def add_batch(
    buffer: Buffer, x: ArrayLike, y: ArrayLike, weights: ArrayLike | None = None, mask: ArrayLike | None = None
) -> Buffer:
    """Append B samples in order, overwriting the oldest once full (jittable, fixed shapes).

    Args:
      buffer: the buffer (capacity C).
      x: (B, d) inputs; y: (B, k) targets.
      weights: optional (B,) per-sample weights ≥ 0 (default 1).
      mask: optional (B,) bool; rows where it is False are skipped (variable-length batches
        inside jit). If more than C rows are added, only the last C are kept.

    Returns:
      The updated buffer.

    Raises:
      ValueError: shapes that do not match the buffer, negative (concrete) weights.
    """
    d, k = buffer.x.shape[1], buffer.y.shape[1]
    xs, ys = np.shape(x), np.shape(y)
    if len(xs) != 2 or xs[1] != d:
        raise ValueError(f"x has shape {xs}; expected (B, {d}) for a buffer with inputs of size {d}")
    b = xs[0]
    if ys != (b, k):
        raise ValueError(f"y has shape {ys}; expected ({b}, {k}) for a buffer with targets of size {k}")
    dtype = buffer.x.dtype
    weights = jnp.ones((b,), dtype) if weights is None else weights
    _check_weights("weights", weights, b)
    if mask is None:
        mask = jnp.ones((b,), bool)
    elif np.shape(mask) != (b,):
        raise ValueError(f"mask has shape {np.shape(mask)}; expected ({b},), one flag per row")
    return _add_batch(buffer, x, y, weights, jnp.asarray(mask, bool))


@jax.jit
def _add_batch(buffer: Buffer, x, y, weights, mask) -> Buffer:
    cap = buffer.x.shape[0]
    dtype = buffer.x.dtype
    rank = jnp.cumsum(mask.astype(jnp.int32)) - 1  # position of each kept row among the added ones
    added = jnp.sum(mask.astype(jnp.int32))
    keep = mask & (rank >= added - cap)  # only the last C of the added rows survive
    slot = jnp.where(keep, (buffer.pointer + rank) % cap, cap)  # cap: out of range → dropped
    return Buffer(
        x=buffer.x.at[slot].set(jnp.asarray(x, dtype), mode="drop"),
        y=buffer.y.at[slot].set(jnp.asarray(y, buffer.y.dtype), mode="drop"),
        weight=buffer.weight.at[slot].set(jnp.asarray(weights, buffer.weight.dtype), mode="drop"),
        pointer=((buffer.pointer + added) % cap).astype(jnp.int32),
        count=jnp.minimum(buffer.count + added, cap).astype(jnp.int32),
    )


def add(buffer: Buffer, x: ArrayLike, y: ArrayLike, weight: ArrayLike = 1.0) -> Buffer:
    """Append one sample x: (d,), y: (k,) with a scalar weight (see :func:`add_batch`)."""
    if np.ndim(x) != 1 or np.ndim(y) != 1:
        raise ValueError(f"x and y have shapes {np.shape(x)}, {np.shape(y)}; expected (d,) and (k,) for one sample")
    if np.shape(weight) != ():
        raise ValueError(f"weight has shape {np.shape(weight)}; expected () for one sample")
    x, y = jnp.asarray(x)[None, :], jnp.asarray(y)[None, :]
    return add_batch(buffer, x, y, jnp.reshape(jnp.asarray(weight, buffer.weight.dtype), (1,)))


def fit_buffer(config: Config, params: Params, buffer: Buffer, queries: ArrayLike) -> LocalFit:
    """:func:`fit` on the samples a buffer holds (empty slots have weight 0 and are ignored)."""
    return fit(config, params, buffer.x, buffer.y, queries, buffer.weight)


def predict_buffer(config: Config, params: Params, buffer: Buffer, queries: ArrayLike) -> jax.Array:
    """:func:`predict` on the samples a buffer holds: (M, k)."""
    return fit_buffer(config, params, buffer, queries).value
