"""Square-root AICO backward pass (mpjax.planning._sqrt_riccati): equals aico._backward in
float64 (singular R, V_T = 0, Q = 0 and Q > 0) and is more accurate in float32 on an
ill-conditioned problem."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mpjax.planning import aico
from mpjax.planning._sqrt_riccati import backward_sqrt
from tests.conftest import float64

N, M, T = 4, 2, 20


def _random_problems(seed: int = 0, batch: int = 4):
    """A batch of random LQ steps: singular R_t (rank 0 … n, R_T included), PD H, q = 0 for the
    first half of the batch and q > 0 (one entry zero) for the second."""
    rng = np.random.default_rng(seed)
    A = np.eye(N) + 0.3 * rng.standard_normal((batch, T, N, N))
    B = rng.standard_normal((batch, T, N, M))
    a = rng.standard_normal((batch, T, N))
    ranks = rng.integers(0, N + 1, size=(batch, T + 1))
    ranks[:, -1] = N - 1  # a singular terminal cost: V̄_T = R_T has no Cholesky factor
    G = rng.standard_normal((batch, T + 1, N, N)) * (np.arange(N)[None, None, None, :] < ranks[..., None, None])
    R = G @ np.swapaxes(G, -1, -2)
    r = np.einsum("btij,btj->bti", R, rng.standard_normal((batch, T + 1, N)))
    C = rng.standard_normal((batch, T, M, M))
    H = C @ np.swapaxes(C, -1, -2) + 0.1 * np.eye(M)
    h = rng.standard_normal((batch, T, M))
    q = rng.uniform(0.01, 0.5, size=(batch, N)) * (np.arange(batch) >= batch // 2)[:, None]
    q[-1, 0] = 0.0
    return A, B, a, R, r, H, h, q


def test_equals_ordinary_recursion_float64():
    with float64():
        ordinary, square_root = jax.jit(aico._backward), jax.jit(backward_sqrt)
        # a Python loop over problems of one shape: one compile each (vmap would compile slower)
        for i, problem in enumerate(zip(*_random_problems(), strict=True)):
            args = [jnp.asarray(x, jnp.float64) for x in problem]
            for name, got, want in zip("oOVv", square_root(*args), ordinary(*args), strict=True):
                got, want = np.asarray(got), np.asarray(want)
                assert got.dtype == np.float64 and np.all(np.isfinite(got)), (i, name)
                assert np.abs(got - want).max() <= 1e-9 * np.abs(want).max(), (i, name)
            assert np.all(got[-1] == 0)  # v_T = 0


def _chain_problem(steps: int = 100, via: int = 50):
    """Two masses on springs (n = 4, m = 2), position weights 1e4 at a via point and state
    weights 1e4 at the end, cheap control on one mass (H = 1e-5) and an expensive one on the
    other (1e3, like a torque-limit penalty): κ(V̄) ≈ 1.4e6 and κ(M) ≈ 8e7, as on the 4-link
    balancing benchmark. Built in float32, so that the float64 reference solves the very same
    problem (no rounding of the data between the two)."""
    dt, k = 0.01, 10.0
    stiffness = np.array([[-2 * k, k], [k, -k]])
    Ac = np.block([[np.zeros((2, 2)), np.eye(2)], [stiffness, -0.1 * np.eye(2)]])
    Bc = np.vstack([np.zeros((2, 2)), np.eye(2)])
    R = np.zeros((steps + 1, 4, 4))
    r = np.zeros((steps + 1, 4))
    R[via] = np.diag([1e4, 1e4, 0.0, 0.0])
    r[via] = R[via] @ np.ones(4)
    R[steps] = 1e4 * np.eye(4)
    r[steps] = R[steps] @ np.full(4, 0.5)
    problem = (
        np.tile(np.eye(4) + dt * Ac, (steps, 1, 1)),
        np.tile(dt * Bc, (steps, 1, 1)),
        np.zeros((steps, 4)),
        R,
        r,
        np.tile(np.diag([1e-5, 1e3]), (steps, 1, 1)),
        np.zeros((steps, 2)),
        np.zeros(4),
    )
    return [np.asarray(x, np.float32) for x in problem]


def _lqr_gains(A, B, R, H):
    """(T, m, n) finite-horizon LQR gains in NumPy float64 (Q = 0: V* = V̄; closed-form reference)."""
    V = np.zeros_like(R[0])
    gains = np.zeros((len(A), B.shape[-1], A.shape[-1]))
    for t in range(len(A) - 1, -1, -1):
        Vbar = V + R[t + 1]
        BtV = B[t].T @ Vbar
        gains[t] = -np.linalg.solve(BtV @ B[t] + H[t], BtV @ A[t])
        V = A[t].T @ Vbar @ (A[t] + B[t] @ gains[t])
    return gains


def test_float32_gains_closer_to_float64_than_ordinary_recursion():
    A, B, a, R, r, H, h, q = _chain_problem()
    O_ref = _lqr_gains(*(x.astype(np.float64) for x in (A, B, R, H)))

    def gain_error(backward):
        O = np.asarray(jax.jit(backward)(A, B, a, R, r, H, h, q)[1])
        assert O.dtype == np.float32
        err = np.linalg.norm(O.astype(np.float64) - O_ref, axis=(1, 2)) / np.linalg.norm(O_ref, axis=(1, 2))
        return err.max()

    ordinary, square_root = gain_error(aico._backward), gain_error(backward_sqrt)
    # measured (max over t): ordinary 9.0e-4, square root 4.4e-6 (ratio ≈ 200)
    assert square_root <= 2e-5, square_root
    assert ordinary >= 10 * square_root, (ordinary, square_root)


def test_shape_errors_name_the_argument():
    A, B, a, R, r, H, h, q = _chain_problem(steps=3, via=1)
    with pytest.raises(ValueError, match=r"R\.shape"):
        backward_sqrt(A, B, a, R[:-1], r, H, h, q)
    with pytest.raises(ValueError, match=r"q\.shape"):
        backward_sqrt(A, B, a, R, r, H, h, q[:2])
