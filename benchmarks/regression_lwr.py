"""LWR rows of benchmark ``regression``: chunked LWR prediction throughput against vectorised NumPy.

Not registered on its own; the ``regression`` benchmark calls :func:`lwr_rows`.

Work: M = 1e5 queries against N ∈ {1e4, 1e5} data points, d ∈ {2, 8} inputs, k = 1 output,
float32, local linear model centred at the query (``mpjax.regression.lwr.predict``, default
chunks), data x ~ U[0, 1]^d, y = sin(2π x₁) + ½ Σ_j cos(3 x_j), queries ~ U[0, 1]^d, diagonal
metric D = I / h² with h = 0.05 (d = 2) or 0.3 (d = 8) (about 60–80 effective neighbours at
N = 1e4), ridge λ = 1e-4. Every (query, point) pair is evaluated (memory-based LWR has no
pruning), so the cost is ∝ M·N. Rate = queries/s = M / time; compile time apart.

Peers (same process, same float32 data, same ridge), both chunked over queries and timed on
the first ``PEER_QUERIES`` queries only, then extrapolated per query to M (the cost per query
is constant; ``peer_queries_timed`` says how many were timed):

* ``numpy centred einsum`` — the textbook vectorised form: for a chunk of queries the
  differences x_i − q (chunk × N × d), the kernel weights, the centred design Z = [1, x_i − q],
  ``np.einsum('mn,mni,mnj->mij', W, Z, Z, optimize=True)`` and ``'mn,mni,nk->mik'`` for the
  normal equations, ``np.linalg.solve`` batched. Chunk: 2²² pairs.
* ``numpy moments GEMM`` — the same algorithm as mpjax in NumPy (distances by the matmul
  expansion about the chunk's query mean, moments W · F as one BLAS matrix product, shifted to
  the query, ``np.linalg.solve`` batched): how much of the speed-up is the algorithm and how much
  is XLA. Chunk: 2²⁵ pairs.

``max_abs_diff`` is the largest difference between the peer's and mpjax's predictions on the
timed queries (a correctness check of the comparison, float32). Quick mode: 256 queries
against 512 and 2048 points.
"""

from __future__ import annotations

import numpy as np

from mpjax.host.bench import row, time_jax, time_python
from mpjax.regression import lwr

QUERIES = 100_000
POINTS = (10_000, 100_000)
DIMS = (2, 8)
QUICK_QUERIES = 256
QUICK_POINTS = (512, 2048)
PEER_QUERIES = 512
BANDWIDTH = {2: 0.05, 8: 0.3}
RIDGE = 1e-4


def _problem(queries: int, points: int, dims: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    x = rng.uniform(size=(points, dims)).astype(np.float32)
    y = (np.sin(2 * np.pi * x[:, 0]) + 0.5 * np.cos(3 * x).sum(axis=1))[:, None].astype(np.float32)
    q = rng.uniform(size=(queries, dims)).astype(np.float32)
    return x, y, q


def _chunks(m: int, size: int):
    for start in range(0, m, size):
        yield slice(start, min(start + size, m))


def numpy_centred(x, y, q, metric, ridge):
    """Textbook vectorised LWR in NumPy (module docstring): (M, k) predictions."""
    n, d = x.shape
    eye = np.eye(d + 1, dtype=x.dtype)
    out = []
    for sl in _chunks(len(q), max(1, 2**22 // n)):
        diff = x[None, :, :] - q[sl, None, :]  # (m, N, d)
        w = np.exp(-np.einsum("mnd,mnd->mn", diff * metric, diff))
        z = np.concatenate([np.ones((*diff.shape[:2], 1), x.dtype), diff], axis=-1)
        a = np.einsum("mn,mni,mnj->mij", w, z, z, optimize=True)
        b = np.einsum("mn,mni,nk->mik", w, z, y, optimize=True)
        out.append(np.linalg.solve(a + ridge * eye, b)[:, 0, :])
    return np.concatenate(out)


def numpy_moments(x, y, q, metric, ridge):
    """mpjax's algorithm in NumPy (module docstring): (M, k) predictions."""
    n, d = x.shape
    k = y.shape[1]
    p = d + 1
    iu, ju = np.triu_indices(p)
    index = np.zeros((p, p), np.int64)
    index[iu, ju] = index[ju, iu] = np.arange(len(iu))
    eye = np.eye(p, dtype=x.dtype)
    out = []
    for sl in _chunks(len(q), max(1, 2**25 // n)):
        qs = q[sl]
        c = qs.mean(axis=0)
        qc, xc = qs - c, x - c
        sq = (qc * metric * qc).sum(1)[:, None] + (xc * metric * xc).sum(1)[None, :] - 2 * (qc * metric) @ xc.T
        w = np.exp(-np.maximum(sq, 0))
        z = np.concatenate([np.ones((n, 1), x.dtype), xc], axis=1)
        feats = np.concatenate([z[:, iu] * z[:, ju], (z[:, :, None] * y[:, None, :]).reshape(n, p * k)], axis=1)
        acc = w @ feats
        a, b = acc[:, index], acc[:, len(iu) :].reshape(-1, p, k)
        t = np.broadcast_to(eye, (len(qs), p, p)).copy()
        t[:, 1:, 0] = c - qs
        a = np.einsum("mij,mjl,mkl->mik", t, a, t)
        b = np.einsum("mij,mjk->mik", t, b)
        out.append(np.linalg.solve(a + ridge * eye, b)[:, 0, :])
    return np.concatenate(out)


PEERS = (("numpy centred einsum", numpy_centred), ("numpy moments GEMM", numpy_moments))


def lwr_rows(quick: bool) -> list[dict]:
    """Rows ``LWR M=… N=… d=…`` (one per peer) for the ``regression`` benchmark."""
    m = QUICK_QUERIES if quick else QUERIES
    rows = []
    for points in QUICK_POINTS if quick else POINTS:
        for dims in DIMS:
            x, y, q = _problem(m, points, dims, seed=points + dims)
            config = lwr.Config(n_inputs=dims)
            params = lwr.default_params(config, bandwidth=BANDWIDTH[dims], ridge=RIDGE)
            timing = time_jax(lambda x, y, q, c=config, p=params: lwr.predict(c, p, x, y, q), x, y, q)
            ours = np.asarray(lwr.predict(config, params, x, y, q[:PEER_QUERIES]))
            metric = np.full((dims,), 1.0 / BANDWIDTH[dims] ** 2, np.float32)
            timed = min(m, PEER_QUERIES)
            common = dict(
                queries=m,
                points=points,
                dims=dims,
                outputs=1,
                bandwidth=BANDWIDTH[dims],
                ridge=RIDGE,
                query_chunk=config.query_chunk,
                data_chunk=config.data_chunk,
                dtype="float32",
                queries_per_s=m / timing.median_s,
            )
            for name, peer in PEERS:
                qs = q[:timed]
                peer_timing = time_python(lambda peer=peer, qs=qs: peer(x, y, qs, metric, np.float32(RIDGE)))
                peer_s = peer_timing.median_s * m / timed
                diff = float(np.max(np.abs(peer(x, y, qs, metric, np.float32(RIDGE)) - ours[:timed])))
                rows.append(
                    row(
                        f"LWR M={m} N={points} d={dims}",
                        timing,
                        name,
                        peer_s,
                        peer_queries_per_s=m / peer_s,
                        peer_queries_timed=timed,
                        max_abs_diff=diff,
                        **common,
                    )
                )
    return rows
