"""Shared numerics: small dense linear algebra and chunked mapping (DESIGN.md rule 13).

Unrolled SPD solves. XLA's batched LU/Cholesky of many tiny matrices calls LAPACK once per
matrix on the CPU and launches poorly-occupied kernels on the GPU. For small static sizes an
unrolled Cholesky factorisation (Python loops over the static size) becomes a few dozen
elementwise operations over the whole batch instead. Both solvers below share that
factorisation and its substitutions; they differ in what they solve and how they are
differentiated, which is why there are two:

* :func:`spd_solve` — one system A x = b, b a vector (``vmap`` it for batches); unrolled for
  n ≤ :data:`SPD_UNROLL_MAX`, else ``jnp.linalg.solve`` (LU); differentiated through the
  unrolled operations (the planar chains' dynamics, tracking controllers).
* :func:`spd_solve_batched` — a batch of systems A X = B with several right-hand sides,
  a: (..., n, n), b: (..., n, k); unrolled for n ≤ ``unroll_max`` (default
  :data:`BATCHED_UNROLL_MAX`), else LAPACK's Cholesky; differentiated implicitly
  (dX = A⁻¹(dB − dA X), reusing the factor) instead of through the factorisation (local
  regression's normal equations).

:func:`jittered_cholesky` factors a PSD covariance with a tiny jitter (search distributions).
:func:`map_chunks` applies a function to fixed-size row chunks of an array (``lax.map``),
padding the last chunk by repeating the last row, so that every chunk has the same shape.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
from jax import lax

from mpjax.types import PyTree

SPD_UNROLL_MAX = 8  # largest n that spd_solve unrolls; larger systems use jnp.linalg.solve
BATCHED_UNROLL_MAX = 16  # default largest n that spd_solve_batched unrolls; larger use LAPACK
_HIGHEST = lax.Precision.HIGHEST


# ---------------------------------------------------------------------------------------------
# Unrolled Cholesky factorisation and substitutions (elementwise over any leading batch axes)


# The unrolled factor: ``chol[i][j]`` (i ≥ j) are (...,) arrays; the entries above the diagonal
# are never read (left None).
_Unrolled = list[list[Any]]


def _unrolled_cholesky(a: jax.Array) -> _Unrolled:
    """Lower Cholesky factor of a: (..., n, n) as nested lists ``chol[i][j]`` (i ≥ j) of (...,)
    arrays; NaN where a is not positive definite."""
    n = a.shape[-1]
    chol: _Unrolled = [[None] * n for _ in range(n)]
    for j in range(n):
        s = a[..., j, j]
        for m in range(j):
            s = s - chol[j][m] * chol[j][m]
        diag = jnp.sqrt(s)
        chol[j][j] = diag
        for i in range(j + 1, n):
            s = a[..., i, j]
            for m in range(j):
                s = s - chol[i][m] * chol[j][m]
            chol[i][j] = s / diag
    return chol


def _unrolled_substitute(chol: _Unrolled, row: Callable, expand: Callable) -> list[jax.Array]:
    """Rows of the solution of L Lᵀ x = b: forward substitution L y = b, then back Lᵀ x = y.

    ``row(i)`` is the i-th row of b; ``expand`` broadcasts an entry of L against a row.
    """
    n = len(chol)
    fwd: list[Any] = [None] * n
    for i in range(n):
        s = row(i)
        for m in range(i):
            s = s - expand(chol[i][m]) * fwd[m]
        fwd[i] = s / expand(chol[i][i])
    sol: list[Any] = [None] * n
    for i in reversed(range(n)):
        s = fwd[i]
        for m in range(i + 1, n):
            s = s - expand(chol[m][i]) * sol[m]
        sol[i] = s / expand(chol[i][i])
    return sol


# ---------------------------------------------------------------------------------------------
# One system, differentiated through the operations


def spd_solve(a: jax.Array, b: jax.Array) -> jax.Array:
    """Solve A x = b for one symmetric positive-definite A (``vmap`` it for batches).

    Args:
      a: (n, n) SPD matrix.
      b: (n,) right-hand side.

    Returns:
      (n,) the solution. Uses an unrolled Cholesky for n ≤ :data:`SPD_UNROLL_MAX`, else
      ``jnp.linalg.solve``; derivatives are taken through these operations.
    """
    n = a.shape[-1]
    if n > SPD_UNROLL_MAX:
        return jnp.linalg.solve(a, b)
    chol = _unrolled_cholesky(a)
    return jnp.stack(_unrolled_substitute(chol, lambda i: b[i], lambda c: c))


# ---------------------------------------------------------------------------------------------
# A batch of systems with several right-hand sides, differentiated implicitly


def _factor(a: jax.Array, unroll_max: int):
    """Cholesky factor of a batch of SPD matrices a: (..., n, n); NaN where not positive definite.

    For n ≤ ``unroll_max`` the unrolled factorisation (nested lists of (...,) arrays: one fused
    pass instead of one LAPACK call per matrix on the CPU); else LAPACK's
    (``jax.scipy.linalg.cho_factor``).
    """
    if a.shape[-1] > unroll_max:
        return jax.scipy.linalg.cho_factor(a, lower=True)
    return _unrolled_cholesky(a)


def _solve_factored(chol, b: jax.Array) -> jax.Array:
    """Solve L Lᵀ X = B with the factor of :func:`_factor`; b: (..., n, k) → (..., n, k)."""
    if isinstance(chol, tuple):
        return jax.scipy.linalg.cho_solve(chol, b)
    sol = _unrolled_substitute(chol, lambda i: b[..., i, :], lambda c: c[..., None])
    return jnp.stack(sol, axis=-2)


@partial(jax.custom_jvp, nondiff_argnums=(2,))
def _spd_solve_implicit(a: jax.Array, b: jax.Array, unroll_max: int) -> jax.Array:
    return _solve_factored(_factor(a, unroll_max), b)


@_spd_solve_implicit.defjvp
def _spd_solve_implicit_jvp(unroll_max, primals, tangents):
    a, b = primals
    da, db = tangents
    chol = _factor(a, unroll_max)
    x = _solve_factored(chol, b)
    return x, _solve_factored(chol, db - jnp.matmul(da, x, precision=_HIGHEST))


def spd_solve_batched(a: jax.Array, b: jax.Array, unroll_max: int = BATCHED_UNROLL_MAX) -> jax.Array:
    """Solve A X = B for a batch of symmetric positive-definite A; NaN where A is not.

    Differentiated implicitly (dX = A⁻¹(dB − dA X), reusing the factor) instead of through the
    factorisation: a smaller graph for derivatives of local fits.

    Args:
      a: (..., n, n) SPD matrices.
      b: (..., n, k) right-hand sides.
      unroll_max: largest n factorised by the unrolled Cholesky (static); larger systems use
        LAPACK's (``jax.scipy.linalg.cho_factor``).

    Returns:
      (..., n, k) the solutions.
    """
    return _spd_solve_implicit(a, b, unroll_max)


# ---------------------------------------------------------------------------------------------
# Covariance factors


def jittered_cholesky(cov: jax.Array) -> jax.Array:
    """Cholesky factor of a PSD (n, n) matrix with a tiny jitter; its diagonal's root if that fails."""
    n = cov.shape[0]
    jitter = jnp.finfo(cov.dtype).eps * (jnp.trace(cov) / n) + jnp.finfo(cov.dtype).tiny
    chol = jnp.linalg.cholesky(cov + jitter * jnp.eye(n, dtype=cov.dtype))
    # rounding can make a rank-deficient Σ fail the factorisation: fall back to its diagonal
    return jnp.where(jnp.all(jnp.isfinite(chol)), chol, jnp.diag(jnp.sqrt(jnp.maximum(jnp.diag(cov), 0.0))))


# ---------------------------------------------------------------------------------------------
# Chunked mapping


def map_chunks(fn: Callable[[jax.Array], PyTree], rows: jax.Array, chunk: int) -> PyTree:
    """Apply ``fn`` to chunks of ``chunk`` rows (``lax.map``) and concatenate its outputs.

    The last chunk is padded to full size by repeating the last row (its padded outputs are
    dropped), so ``fn`` sees one shape and compiles once, and ``fn`` sees whole chunks (it may
    use statistics of a chunk, as LWR's block expansion point does). ``lax.map(f, rows,
    batch_size=chunk)`` is not a drop-in replacement: it maps a per-row ``f`` and computes the
    remainder in a smaller call, which changes the rounding (measured on the CPU, float32 and
    float64: LAWER's row-wise kernel products differ in the last bits when ``chunk`` does not
    divide M; LWR differs even when it does, its chunk statistics becoming per-row).

    Args:
      fn: (c, ...) rows → a pytree of arrays with a leading axis of c.
      rows: (M, ...) rows, M ≥ 1.
      chunk: rows per chunk c (capped at M).

    Returns:
      ``fn``'s pytree with leading axes of M.
    """
    m = rows.shape[0]
    c = min(chunk, m)
    chunks = math.ceil(m / c)
    pad = [(0, chunks * c - m)] + [(0, 0)] * (rows.ndim - 1)
    padded = jnp.pad(rows, pad, mode="edge")
    out = lax.map(fn, padded.reshape(chunks, c, *rows.shape[1:]))
    return jax.tree.map(lambda v: v.reshape((chunks * c, *v.shape[2:]))[:m], out)
