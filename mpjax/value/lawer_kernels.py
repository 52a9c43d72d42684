"""LAWER's kernel storages: the operators one FQI iteration applies to its data set (thesis Ch. 4).

Notation (N samples in kernel-bandwidth units, :class:`Samples`; queries q are the states
{s_i} (``which="s"``) or the successors {s'_i} (``which="n"``); lawer.py has the algorithm):

  x̃_j      = √D (s_j − s̄),  x̃'_j = √D (s'_j − s̄),  x̃^q_j = [x̃_j, √D_A (a_j − ā)]   coordinates
  w_qj     = exp(−|x̃_j − x̃_q|²)                       state kernel (invalid samples: 0)
  w^Q_ij   = w_ij exp(−|x̃^a_j − x̃^a_i|²)              product kernel of the Q fit (thesis Eq. 4.15)
  H_ij     = w^Q_ij g_iᵀ z_ij,  g_i = (Z_iᵀ W_i Z_i + Λ)⁻¹ e₀,  z_ij = [1, x̃^q_j − x̃^q_i]   the Q map
  V(q)     = β₀ of the local linear fit in [1, x̃ − x̃_q] of the targets Q̃ with weights w_qj u_j  (Eq. 4.16)

Structure exploited (one FQI run = one data set, L iterations): the kernels and the Q design do
not change across the iterations, so a storage is built once per run (``build``) and each
iteration is a few kernel–matrix products:

* Q at the data points is a fixed linear map of the targets, Q = H Q̃ (one (1+ds+da)² solve
  per sample for the g_i, once).
* The advantage statistics m_A, σ²_A are state-kernel products at {s_i} (:meth:`KernelStorage.smooth`).
* The V fit needs, at the 2N queries {s_i} ∪ {s'_i}, the moments Σ_j w_qj u_j [z zᵀ, z Q̃]: one
  kernel matrix times an (N × P) matrix, P = 1 + 2ds + ds(ds+1)/2 + 1, accumulated about the
  data mean and shifted exactly to each query (:func:`solve_moments`).

The three storages (``lawer.Config.kernel``; ``lawer.Config.mode(N)`` picks one per run):

* :class:`DenseKernels` — the N × N state kernels at {s_i} and {s'_i} and H, stored (3N² floats;
  2.7 GB at N = 15000 in float32). Each iteration streams them 1–4 times (Q, m_A, σ_A, V, bound).
* :class:`ChunkedKernels` — nothing of size N²: each kernel product recomputes its kernel in
  blocks of ``query_chunk`` queries (``lax.map``); Q uses the factorised form
  Q_i = g_iᵀ Σ_j w^Q_ij z_ij Q̃_j. Memory O(query_chunk · N); for N beyond the dense limit.
* :class:`NeighbourKernels` — the kernels truncated to the ``n_neighbours`` nearest samples
  (state distance) of each query, found once per run (chunked top-k); the Q fit uses the same
  neighbour sets with the product kernel, the V fit exact pair differences (no moment shift,
  no jitter). Storage O(N K (ds + 1)(ds + 2)/2) (the pair design products are stored),
  iterations O(N K). An approximation: ``truncated_weight`` is the largest state-kernel weight
  left out (the (K+1)-th neighbour's, over all queries); exact when K ≥ N.

All three implement :class:`KernelStorage`, the few operators the iteration needs —
:meth:`~KernelStorage.targets` (Q̃ as the storage reads it: neighbour lists gather it once per
iteration), :meth:`~KernelStorage.q_map` (Q = H Q̃), :meth:`~KernelStorage.smooth`
(Σ_j w_ij c_j at {s_i}), :meth:`~KernelStorage.v_fits` (Eq. 4.16 at {s_i} and {s'_i}, before
the bounds), :meth:`~KernelStorage.near_max` / :meth:`~KernelStorage.near_min` (max / min of Q̃
over the samples with w_qj > ``bound_threshold``, §4.4.1) — and the fields ``row_sum``,
``nearest_s``, ``nearest_n``, ``truncated_weight``; :data:`STORAGES` maps ``Config.mode(N)`` to
the class, so the iteration (lawer.py) never asks which one it has. Dense and chunked agree to
rounding; neighbours agrees with them when K ≥ N.

Local fits (shared with lawer.py): every fit is ridge regression with the design expanded at the
query, so the prediction is β₀; :func:`add_ridge` adds λ Σ_j W_j on the slopes (``"relative"``)
or λI (``"absolute"``); moments shifted from the data mean to a query get the jitter
10 ε Σ_j w_j (1 + |x̃_q|²) on the slope diagonal (lawer.py, **Chosen**).

References: G. Neumann, PhD thesis (TU Graz 2012), Ch. 4 (Eqs. 4.15–4.16, the ridge footnote,
§4.4.1); C. G. Atkeson, A. W. Moore, S. Schaal, "Locally weighted learning", AI Review 11 (1997).
"""

from __future__ import annotations

import abc
import math
from typing import TYPE_CHECKING, Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from mpjax._linalg import map_chunks, spd_solve_batched
from mpjax._struct import pytree_dataclass
from mpjax.regression.kernels import sq_dist_matrix
from mpjax.regression.lwr import shift_moments

if TYPE_CHECKING:
    from mpjax.value.lawer import Config

__all__ = [
    "HIGHEST",
    "STORAGES",
    "ChunkedKernels",
    "DenseKernels",
    "KernelStorage",
    "NeighbourKernels",
    "NeighbourTargets",
    "Samples",
    "add_ridge",
    "moment_columns",
    "solve_moments",
    "unit_sq_dist",
]

HIGHEST = lax.Precision.HIGHEST


# ---------------------------------------------------------------------------------------------
# Distances, gathers and local fits from moments


def unit_sq_dist(q: jax.Array, x: jax.Array) -> jax.Array:
    """(Mq, N) squared distances between queries q (Mq, d) and samples x (N, d) in bandwidth units."""
    return sq_dist_matrix(q, x, jnp.ones((q.shape[1],), q.dtype))


def _gather(v: jax.Array, idx: jax.Array) -> jax.Array:
    """v[idx], materialised: an optimisation barrier keeps XLA from re-doing the gather inside
    every reduction that uses it (measured 5-10x slower on the CPU without it). XLA merges the
    identical gathers of one iteration (Q, V fit and bound at {s_i} read one Q̃[idx_s])."""
    return lax.optimization_barrier(v[idx])


def moment_columns(x: jax.Array, y: jax.Array, u: jax.Array) -> jax.Array:
    """Per-sample columns u_j [1, x_j, x_j x_jᵀ (upper), y_j, x_j ⊗ y_j]: (N, P); x (N, d), y (N, k), u (N,)."""
    n, d = x.shape
    iu, ju = np.triu_indices(d + 1)
    z = jnp.concatenate([jnp.ones((n, 1), x.dtype), x], axis=1)
    zy = (z[:, :, None] * y[:, None, :]).reshape(n, -1)
    return u[:, None] * jnp.concatenate([z[:, iu] * z[:, ju], zy], axis=1)


def _jitter(a: jax.Array, queries: jax.Array) -> jax.Array:
    """Add 10 ε a₀₀ (1 + |q|²) to the slope diagonal of moments shifted from the origin to q.

    The shift cancels terms of size |q|² a₀₀; its rounding (a few ε |q|² a₀₀) could make an
    isolated sample's design indefinite. The jitter is far below the statistical scale of the
    slope moments (≈ a₀₀ / 2 in bandwidth units) for |q| ≲ 100 bandwidths in float32.
    """
    n = a.shape[-1]
    eps = jnp.finfo(a.dtype).eps
    scale = 10.0 * eps * a[:, 0, 0] * (1.0 + jnp.sum(queries * queries, axis=1))  # (Q,)
    diag = jnp.concatenate([jnp.zeros((1,), a.dtype), jnp.ones((n - 1,), a.dtype)])
    return a + scale[:, None, None] * jnp.diag(diag)[None, :, :]


def add_ridge(a: jax.Array, ridge: jax.Array, form: str) -> jax.Array:
    """The ridge term of a local fit's normal matrix a (..., n, n), design z = [1, x̃ − x̃_q].

    ``"relative"``: λ Σ_j W_j on the slope diagonal only (scale-free in the weights, the offset
    β₀ = the prediction unpenalised); ``"absolute"``: λ I (offset included). A fit with no weight
    at all (Σ_j W_j = 0) gets I added under ``"relative"``: β = 0 instead of 0/0.
    """
    n = a.shape[-1]
    lead = (1,) * (a.ndim - 2)
    eye = jnp.eye(n, dtype=a.dtype).reshape((*lead, n, n))
    if form == "absolute":
        return a + ridge * eye
    slopes = jnp.diag(jnp.concatenate([jnp.zeros((1,), a.dtype), jnp.ones((n - 1,), a.dtype)])).reshape((*lead, n, n))
    total = a[..., 0:1, 0:1]
    empty = (total <= 0.0).astype(a.dtype)  # no weight at all: β = 0 instead of 0/0
    return a + ridge * total * slopes + empty * eye


def _gram_index(n: int) -> np.ndarray:
    """(n, n) positions of z_a z_b (a ≤ b, either order) in the upper-triangle moment columns."""
    iu, ju = np.triu_indices(n)
    index = np.zeros((n, n), np.int64)
    index[iu, ju] = index[ju, iu] = np.arange(len(iu))
    return index


def solve_moments(m: jax.Array, queries: jax.Array, k: int, ridge: jax.Array, form: str) -> tuple[jax.Array, jax.Array]:
    """Local linear predictions at the queries from moments about the origin.

    Args:
      m: (Q, P) Σ_j w_qj columns of :func:`moment_columns`.
      queries: (Q, d) query coordinates (same units as the moments).
      k: number of targets.
      ridge: () λ.
      form: ``"relative"`` or ``"absolute"`` (:func:`add_ridge`).

    Returns:
      (prediction (Q, k), weight sum (Q,)).
    """
    q, d = queries.shape
    n = d + 1
    a = m[:, _gram_index(n)]  # (Q, n, n)
    b = m[:, n * (n + 1) // 2 :].reshape(q, n, k)
    a, b = shift_moments(a, b, -queries)  # expand at the query: z = [1, x − q]
    a = _jitter(a, queries)
    beta = spd_solve_batched(add_ridge(a, ridge, form), b)  # ridge footnote of Ch. 4
    return beta[:, 0, :], a[:, 0, 0]


def _q_system(m: jax.Array, xq: jax.Array, ridge: jax.Array, form: str) -> jax.Array:
    """Z_iᵀ W_i Z_i + Λ expanded at each sample, from origin moments m (N, P) with k = 1: (N, p, p)."""
    n, d = xq.shape
    p = d + 1
    a = m[:, _gram_index(p)]
    b = m[:, p * (p + 1) // 2 :].reshape(n, p, 1)
    a, _ = shift_moments(a, b, -xq)
    return add_ridge(_jitter(a, xq), ridge, form)


def _solve_e0(a_q: jax.Array) -> jax.Array:
    """Rows g_i = (Z_iᵀ W_i Z_i + Λ)⁻¹ e₀ of the Q solve (one per sample): a_q (N, p, p) → (N, p)."""
    n, p, _ = a_q.shape
    e0 = jnp.zeros((n, p, 1), a_q.dtype).at[:, 0, 0].set(1.0)
    return spd_solve_batched(a_q, e0)[:, :, 0]


# ---------------------------------------------------------------------------------------------
# The shared part: the data in bandwidth units


@pytree_dataclass
class Samples:
    """The data set as every storage reads it (module notation); shapes for N samples.

    Attributes:
      valid: (N,) bool, the used rows of the buffer.
      xs: (N, ds) states x̃_j = √D (s_j − s̄) (0 − s̄ in invalid rows).
      xn: (N, ds) successors x̃'_j (0 in invalid rows).
      xq: (N, ds + da) state-actions [x̃_j, √D_A (a_j − ā)].
    """

    valid: jax.Array
    xs: jax.Array
    xn: jax.Array
    xq: jax.Array

    def queries(self, which: str) -> jax.Array:
        """The query coordinates: the states {x̃_i} (``"s"``) or the successors {x̃'_i} (``"n"``): (N, ds)."""
        return self.xs if which == "s" else self.xn


@pytree_dataclass
class KernelStorage(abc.ABC):
    """The operators one FQI iteration applies, with what every storage holds besides its kernels.

    Each storage's ``build(config, samples, ridge)`` fills the fields; the iteration calls, per
    iteration, :meth:`targets` once, then :meth:`q_map`, :meth:`smooth`, :meth:`v_fits`,
    :meth:`near_max` and :meth:`near_min` on what it returned. Queries: ``which="s"`` the states
    {s_i}, ``"n"`` the successors {s'_i}.

    Attributes:
      samples: the :class:`Samples`.
      row_sum: (N,) Σ_j w_ij at the queries {s_i}.
      nearest_s, nearest_n: (N,) int32, the valid sample of smallest state distance to each
        query (the upper bound's fallback).
      truncated_weight: () the largest state-kernel weight the storage leaves out (0 unless
        :class:`NeighbourKernels` with K < N).
    """

    samples: Samples
    row_sum: jax.Array
    nearest_s: jax.Array
    nearest_n: jax.Array
    truncated_weight: jax.Array

    @classmethod
    @abc.abstractmethod
    def build(cls, config: Config, samples: Samples, ridge: jax.Array) -> KernelStorage:
        """The storage of one data set; ridge () λ in the data's dtype (it sets the dtype of the weights)."""

    @abc.abstractmethod
    def targets(self, y: jax.Array) -> Any:
        """The targets Q̃ (N,) as this storage's operators read them (one gather for all of an
        iteration's reads where the storage gathers): pass the result to the methods below."""

    @abc.abstractmethod
    def q_map(self, config: Config, ty: Any) -> jax.Array:
        """Q_{k+1}(s_i, a_i) = Σ_j H_ij Q̃_j (thesis Eq. 4.15 at the data points): (N,)."""

    @abc.abstractmethod
    def smooth(self, config: Config, cols: jax.Array) -> jax.Array:
        """Σ_j w_ij cols_j at the queries {s_i}: cols (N, c) → (N, c)."""

    @abc.abstractmethod
    def v_fits(self, config: Config, ty: Any, u: jax.Array, ridge: jax.Array) -> tuple[jax.Array, jax.Array]:
        """The local linear fits of Eq. 4.16 (before the bounds) at {s_i} and at {s'_i}: ((N,), (N,))."""

    @abc.abstractmethod
    def near_max(self, config: Config, which: str, ty: Any) -> jax.Array:
        """max_{j: w_qj > threshold} Q̃_j at each query (−inf where no sample qualifies; §4.4.1): (N,)."""

    @abc.abstractmethod
    def near_min(self, config: Config, which: str, ty: Any) -> jax.Array:
        """min_{j: w_qj > threshold} Q̃_j at each query (+inf where no sample qualifies): (N,)."""


class _MomentFits(KernelStorage):
    """The operators on full kernel rows, shared by the dense and chunked storages: the targets
    are read as they are, the V fits from moments. A subclass provides :meth:`apply` and
    :meth:`near_max`."""

    @abc.abstractmethod
    def apply(self, config: Config, which: str, cols: jax.Array) -> jax.Array:
        """Σ_j w_qj cols_j at the queries {s_i} (``"s"``) or {s'_i} (``"n"``): cols (N, c) → (N, c)."""

    def targets(self, y: jax.Array) -> jax.Array:
        """Q̃ itself (N,): every row of the kernel reads all samples."""
        return y

    def smooth(self, config: Config, cols: jax.Array) -> jax.Array:
        """Σ_j w_ij cols_j at the queries {s_i}: cols (N, c) → (N, c)."""
        return self.apply(config, "s", cols)

    def v_fits(self, config: Config, ty: jax.Array, u: jax.Array, ridge: jax.Array) -> tuple[jax.Array, jax.Array]:
        """Eq. 4.16 at {s_i} and {s'_i} from the moments of one set of columns u_j [z zᵀ, z Q̃_j]: ((N,), (N,))."""
        x = self.samples
        cols = moment_columns(x.xs, ty[:, None], u)
        fit_s = solve_moments(self.apply(config, "s", cols), x.xs, 1, ridge, config.ridge_form)[0][:, 0]
        fit_n = solve_moments(self.apply(config, "n", cols), x.xn, 1, ridge, config.ridge_form)[0][:, 0]
        return fit_s, fit_n

    def near_min(self, config: Config, which: str, ty: jax.Array) -> jax.Array:
        """min_{j: w_qj > threshold} Q̃_j at each query (+inf where no sample qualifies): (N,)."""
        return -self.near_max(config, which, -ty)


# ---------------------------------------------------------------------------------------------
# Dense: the N × N kernels stored


@pytree_dataclass
class DenseKernels(_MomentFits):
    """The stored N × N state kernels and Q map (module docstring).

    Attributes (besides :class:`KernelStorage`'s):
      ws, wn: (N, N) state kernels w_qj at the queries {s_i}, {s'_i} (0 for invalid samples j).
      hat: (N, N) the Q map H.
    """

    ws: jax.Array
    wn: jax.Array
    hat: jax.Array

    @classmethod
    def build(cls, config: Config, samples: Samples, ridge: jax.Array) -> DenseKernels:
        """The kernels and the Q map of one data set; ridge () λ in the data's dtype."""
        valid, xs, xn, xq = samples.valid, samples.xs, samples.xn, samples.xq
        n, ds = xs.shape
        xa = xq[:, ds:]
        d2s = jnp.where(valid[None, :], unit_sq_dist(xs, xs), jnp.inf)
        d2n = jnp.where(valid[None, :], unit_sq_dist(xn, xs), jnp.inf)
        ws, wn = jnp.exp(-d2s), jnp.exp(-d2n)
        wq = ws * jnp.exp(-unit_sq_dist(xa, xa))  # product kernel of Eq. 4.15
        vmask = valid.astype(ridge.dtype)
        cols = moment_columns(xq, jnp.zeros((n, 1), ridge.dtype), vmask)
        g = _solve_e0(_q_system(jnp.matmul(wq, cols, precision=HIGHEST), xq, ridge, config.ridge_form))
        c = g[:, 0] - jnp.sum(g[:, 1:] * xq, axis=1)
        hat = wq * (c[:, None] + jnp.matmul(g[:, 1:], xq.T, precision=HIGHEST))  # H_ij = w^Q_ij g_iᵀ z_ij
        return cls(
            samples=samples,
            row_sum=jnp.sum(ws, axis=1),
            nearest_s=jnp.argmin(d2s, axis=1).astype(jnp.int32),  # by distance: far weights underflow
            nearest_n=jnp.argmin(d2n, axis=1).astype(jnp.int32),
            truncated_weight=jnp.zeros((), ridge.dtype),
            ws=ws,
            wn=wn,
            hat=hat,
        )

    def apply(self, config: Config, which: str, cols: jax.Array) -> jax.Array:
        """Σ_j w_qj cols_j at the queries {s_i} (``"s"``) or {s'_i} (``"n"``): cols (N, c) → (N, c)."""
        return jnp.matmul(self.ws if which == "s" else self.wn, cols, precision=HIGHEST)

    def q_map(self, config: Config, y: jax.Array) -> jax.Array:
        """Q_{k+1}(s_i, a_i) = Σ_j H_ij Q̃_j (thesis Eq. 4.15 at the data points): y (N,) → (N,)."""
        return jnp.matmul(self.hat, y, precision=HIGHEST)

    def near_max(self, config: Config, which: str, y: jax.Array) -> jax.Array:
        """max_{j: w_qj > threshold} y_j at each query (−inf where no sample qualifies): (N,)."""
        w = self.ws if which == "s" else self.wn
        return jnp.max(jnp.where(w > config.bound_threshold, y[None, :], -jnp.inf), axis=1)


# ---------------------------------------------------------------------------------------------
# Chunked: every kernel product recomputes its kernel, query_chunk queries at a time


def _kernel_products(
    config: Config, queries: jax.Array, data: jax.Array, valid: jax.Array, cols: jax.Array
) -> jax.Array:
    """Σ_j exp(−|x_j − q|²) cols_j over the valid samples x_j of ``data``, per query: (Mq, c)."""
    vmask = valid.astype(cols.dtype)

    def block(q):
        return jnp.matmul(jnp.exp(-unit_sq_dist(q, data)) * vmask[None, :], cols, precision=HIGHEST)

    return map_chunks(block, queries, config.query_chunk)


@pytree_dataclass
class ChunkedKernels(_MomentFits):
    """Nothing of size N²: the kernels are recomputed in query blocks by every product (module docstring).

    Attributes (besides :class:`KernelStorage`'s):
      g: (N, 1 + ds + da) rows g_i of the Q solve (the factorised Q map).
    """

    g: jax.Array

    @classmethod
    def build(cls, config: Config, samples: Samples, ridge: jax.Array) -> ChunkedKernels:
        """The Q solve's rows, row sums and nearest samples of one data set; ridge () λ in the data's dtype."""
        valid, xs, xn, xq = samples.valid, samples.xs, samples.xn, samples.xq
        n = xs.shape[0]
        vmask = valid.astype(ridge.dtype)
        cols = moment_columns(xq, jnp.zeros((n, 1), ridge.dtype), vmask)
        g = _solve_e0(_q_system(_kernel_products(config, xq, xq, valid, cols), xq, ridge, config.ridge_form))

        def near_block(q):
            d2 = jnp.where(valid[None, :], unit_sq_dist(q, xs), jnp.inf)
            return jnp.argmin(d2, axis=1).astype(jnp.int32)

        return cls(
            samples=samples,
            row_sum=_kernel_products(config, xs, xs, valid, vmask[:, None])[:, 0],
            nearest_s=map_chunks(near_block, xs, config.query_chunk),
            nearest_n=map_chunks(near_block, xn, config.query_chunk),
            truncated_weight=jnp.zeros((), ridge.dtype),
            g=g,
        )

    def apply(self, config: Config, which: str, cols: jax.Array) -> jax.Array:
        """Σ_j w_qj cols_j at the queries {s_i} (``"s"``) or {s'_i} (``"n"``): cols (N, c) → (N, c)."""
        x = self.samples
        return _kernel_products(config, x.queries(which), x.xs, x.valid, cols)

    def q_map(self, config: Config, y: jax.Array) -> jax.Array:
        """Q_i = g_iᵀ Σ_j w^Q_ij [1, x̃^q_j − x̃^q_i] Q̃_j (thesis Eq. 4.15, factorised): y (N,) → (N,)."""
        x = self.samples
        xq = x.xq
        cols = jnp.concatenate([y[:, None], xq * y[:, None]], axis=1)
        m = _kernel_products(config, xq, xq, x.valid, cols)  # (N, 1 + d)
        b = jnp.concatenate([m[:, :1], m[:, 1:] - xq * m[:, :1]], axis=1)
        return jnp.sum(self.g * b, axis=1)

    def near_max(self, config: Config, which: str, y: jax.Array) -> jax.Array:
        """max_{j: w_qj > threshold} y_j at each query (−inf where no sample qualifies): (N,)."""
        x = self.samples
        limit = -math.log(config.bound_threshold)  # w > thr ⇔ squared distance < −ln thr

        def block(q):
            near = (unit_sq_dist(q, x.xs) < limit) & x.valid[None, :]
            return jnp.max(jnp.where(near, y[None, :], -jnp.inf), axis=1)

        return map_chunks(block, x.queries(which), config.query_chunk)


# ---------------------------------------------------------------------------------------------
# Neighbours: the kernels truncated to the K nearest samples of each query


def _neighbours(
    config: Config, queries: jax.Array, data: jax.Array, valid: jax.Array, k: int
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Indices (Q, K) and squared distances (Q, K) of the K nearest valid samples; (K+1)-th distance (Q,)."""
    big = jnp.asarray(jnp.finfo(data.dtype).max, data.dtype)
    kk = min(k + 1, data.shape[0])

    def block(q):
        d2 = jnp.where(valid[None, :], unit_sq_dist(q, data), big)
        neg, idx = lax.top_k(-d2, kk)
        return idx.astype(jnp.int32), -neg

    idx, d2 = map_chunks(block, queries, config.query_chunk)
    if kk > k:
        return idx[:, :k], d2[:, :k], d2[:, k]
    return idx, d2, jnp.full((queries.shape[0],), big, data.dtype)


def _pair_index(d: int) -> np.ndarray:
    """(d+1, d+1) positions of z_a z_b in the pair features [1, dx, dx_a dx_b (a ≤ b)]."""
    index = np.zeros((d + 1, d + 1), np.int64)
    index[0, :] = index[:, 0] = np.arange(d + 1)
    for pos, (i, j) in enumerate(zip(*np.triu_indices(d), strict=True)):
        index[i + 1, j + 1] = index[j + 1, i + 1] = d + 1 + pos
    return index


def _pair_features(dx: jax.Array) -> jax.Array:
    """Per-pair design products [1, dx, dx_a dx_b (a ≤ b)] of dx (Q, K, d), laid out (Q, c, K)."""
    iu, ju = np.triu_indices(dx.shape[2])
    feats = jnp.concatenate([jnp.ones_like(dx[:, :, :1]), dx, dx[:, :, iu] * dx[:, :, ju]], axis=2)
    return jnp.swapaxes(feats, 1, 2)


def _pair_fit(w: jax.Array, feats: jax.Array, y: jax.Array, ridge: jax.Array, form: str) -> jax.Array:
    """Local linear predictions β₀ from explicit pairs (designs z = [1, dx] expanded at the query).

    Args:
      w: (Q, K) pair weights.
      feats: (Q, c, K) :func:`_pair_features` of the pair differences dx = x̃_j − x̃_q.
      y: (Q, K) pair targets.
      ridge: () λ.
      form: ``"relative"`` or ``"absolute"`` (:func:`add_ridge`).

    Returns:
      (Q,) predictions.
    """
    c = feats.shape[1]
    d = round((math.sqrt(8 * c + 1) - 3) / 2)  # c = (d + 1)(d + 2) / 2
    m = jnp.einsum("qk,qck->qc", w, feats, precision=HIGHEST)  # contiguous K: one dot per feature
    # All c features, of which the first d + 1 are used: slicing feats costs a copy (measured 2x slower).
    b = jnp.einsum("qk,qck->qc", w * y, feats, precision=HIGHEST)[:, : d + 1]
    a = add_ridge(m[:, _pair_index(d)], ridge, form)
    return spd_solve_batched(a, b[:, :, None])[:, 0, 0]


@pytree_dataclass
class NeighbourTargets:
    """The targets Q̃ at each query's neighbours (:meth:`NeighbourKernels.targets`).

    Attributes:
      at_s, at_n: (N, K) Q̃ at the neighbours idx_s of {s_i} and idx_n of {s'_i}.
    """

    at_s: jax.Array
    at_n: jax.Array

    def at(self, which: str) -> jax.Array:
        """(N, K) Q̃ at the neighbours of the queries {s_i} (``"s"``) or {s'_i} (``"n"``)."""
        return self.at_s if which == "s" else self.at_n


@pytree_dataclass
class NeighbourKernels(KernelStorage):
    """The kernels truncated to the K nearest samples of each query (module docstring).

    Attributes (besides :class:`KernelStorage`'s):
      idx_s, idx_n: (N, K) int32 neighbour indices of the queries {s_i}, {s'_i} (nearest first).
      ws, wn: (N, K) their state kernel weights (0 for invalid samples).
      hat: (N, K) the Q map H on the neighbours idx_s.
      zs, zn: (N, c, K) pair design products [1, Δ, Δ_a Δ_b] of the neighbours, Δ = x̃_j − x̃_q,
        c = (ds + 1)(ds + 2)/2.
    """

    idx_s: jax.Array
    idx_n: jax.Array
    ws: jax.Array
    wn: jax.Array
    hat: jax.Array
    zs: jax.Array
    zn: jax.Array

    def _rows(self, which: str) -> tuple[jax.Array, jax.Array, jax.Array]:
        """(indices (N, K), weights (N, K), pair designs (N, c, K)) of the queries {s_i} or {s'_i}."""
        return (self.idx_s, self.ws, self.zs) if which == "s" else (self.idx_n, self.wn, self.zn)

    @classmethod
    def build(cls, config: Config, samples: Samples, ridge: jax.Array) -> NeighbourKernels:
        """The neighbour lists, weights, Q map and pair designs of one data set; ridge () λ in the data's dtype."""
        valid, xs, xn, xq = samples.valid, samples.xs, samples.xn, samples.xq
        n, ds = xs.shape
        dtype = ridge.dtype
        vmask = valid.astype(dtype)
        k = min(config.n_neighbours, n)
        idx_s, d2_s, out_s = _neighbours(config, xs, xs, valid, k)
        idx_n, d2_n, out_n = _neighbours(config, xn, xs, valid, k)
        ws = jnp.exp(-d2_s) * vmask[idx_s]
        wn = jnp.exp(-d2_n) * vmask[idx_n]
        dq = xq[idx_s] - xq[:, None, :]  # (N, K, p − 1) exact pairwise differences
        wq = ws * jnp.exp(-jnp.sum(jnp.square(dq[:, :, ds:]), axis=2))  # product kernel of Eq. 4.15
        z = jnp.concatenate([jnp.ones((n, k, 1), dtype), dq], axis=2)
        g = _solve_e0(add_ridge(jnp.einsum("qk,qka,qkb->qab", wq, z, z, precision=HIGHEST), ridge, config.ridge_form))
        truncated = jnp.maximum(
            jnp.max(jnp.where(valid, jnp.exp(-out_s), 0.0)), jnp.max(jnp.where(valid, jnp.exp(-out_n), 0.0))
        )
        return cls(
            samples=samples,
            row_sum=jnp.sum(ws, axis=1),
            nearest_s=idx_s[:, 0],
            nearest_n=idx_n[:, 0],
            truncated_weight=truncated.astype(dtype),
            idx_s=idx_s,
            idx_n=idx_n,
            ws=ws,
            wn=wn,
            hat=wq * jnp.einsum("qkp,qp->qk", z, g, precision=HIGHEST),  # H_ij = w^Q_ij g_iᵀ z_ij
            zs=_pair_features(dq[:, :, :ds]),  # (N, c, K), constant over the iterations
            zn=_pair_features(xs[idx_n] - xn[:, None, :]),
        )

    def smooth(self, config: Config, cols: jax.Array) -> jax.Array:
        """Σ_j w_ij cols_j over the neighbours of the queries {s_i}: cols (N, c) → (N, c)."""
        if cols.shape[1] == 1:
            return jnp.sum(self.ws * _gather(cols[:, 0], self.idx_s), axis=1)[:, None]
        return jnp.einsum("qk,qkc->qc", self.ws, cols[self.idx_s], precision=HIGHEST)

    def targets(self, y: jax.Array) -> NeighbourTargets:
        """Q̃ gathered once per query set, for the Q map, the V fits and the bounds of one iteration."""
        return NeighbourTargets(at_s=_gather(y, self.idx_s), at_n=_gather(y, self.idx_n))

    def q_map(self, config: Config, ty: NeighbourTargets) -> jax.Array:
        """Q_{k+1}(s_i, a_i) = Σ_j H_ij Q̃_j over the neighbours (thesis Eq. 4.15): (N,)."""
        return jnp.sum(self.hat * ty.at_s, axis=1)

    def v_fits(
        self, config: Config, ty: NeighbourTargets, u: jax.Array, ridge: jax.Array
    ) -> tuple[jax.Array, jax.Array]:
        """Eq. 4.16 at {s_i} and {s'_i} from the exact pair designs (gathers of u and Q̃ only): ((N,), (N,))."""
        fits = []
        for which in "sn":
            idx, w, z = self._rows(which)
            wu = lax.optimization_barrier(w * _gather(u, idx))
            fits.append(_pair_fit(wu, z, ty.at(which), ridge, config.ridge_form))
        return fits[0], fits[1]

    def near_max(self, config: Config, which: str, ty: NeighbourTargets) -> jax.Array:
        """max_{j: w_qj > threshold} Q̃_j over each query's neighbours (−inf where none qualifies): (N,)."""
        w = self._rows(which)[1]
        return jnp.max(jnp.where(w > config.bound_threshold, ty.at(which), -jnp.inf), axis=1)

    def near_min(self, config: Config, which: str, ty: NeighbourTargets) -> jax.Array:
        """min_{j: w_qj > threshold} Q̃_j over each query's neighbours (+inf where none qualifies): (N,)."""
        w = self._rows(which)[1]
        return jnp.min(jnp.where(w > config.bound_threshold, ty.at(which), jnp.inf), axis=1)


STORAGES: dict[str, type[KernelStorage]] = {
    "dense": DenseKernels,
    "chunked": ChunkedKernels,
    "neighbours": NeighbourKernels,
}
