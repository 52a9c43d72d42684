"""Gaussian kernels: both conventions, diagonal and full metrics, gradients, pairwise matrices, bad input."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mpjax.regression import kernels

D = 3
RNG = np.random.default_rng(0)
X = RNG.normal(size=(7, D))
Y = RNG.normal(size=(5, D))
DIAG = np.array([0.5, 2.0, 1.0])
_A = RNG.normal(size=(D, D))
FULL = _A @ _A.T / D + 0.1 * np.eye(D)
METRICS = {"diag": DIAG, "full": FULL}


def _quad(x, y, m):
    delta = x - y
    m = np.diag(m) if m.ndim == 1 else m
    return float(delta @ m @ delta)


@pytest.mark.parametrize("kind", METRICS)
def test_values_both_conventions(x64, kind):
    m = METRICS[kind]
    x, y = X[0], Y[0]
    q = _quad(x, y, m)
    np.testing.assert_allclose(kernels.sq_dist(x, y, m), q, rtol=1e-13)
    np.testing.assert_allclose(kernels.gaussian(x, y, m), np.exp(-q), rtol=1e-13)  # thesis: no ½
    np.testing.assert_allclose(kernels.rbf(x, y, m, 0.5625), 0.5625 * np.exp(-0.5 * q), rtol=1e-13)
    # rbf(x, y, W, σ²) = σ² gaussian(x, y, W / 2)
    np.testing.assert_allclose(kernels.rbf(x, y, m, 2.0), 2.0 * kernels.gaussian(x, y, m / 2), rtol=1e-13)
    np.testing.assert_allclose(kernels.rbf(x, x, m, 0.7), 0.7, rtol=1e-15)


@pytest.mark.parametrize("kind", METRICS)
def test_gradients_equal_autodiff(x64, kind):
    m = METRICS[kind]
    x, y = X[1], Y[2]
    np.testing.assert_allclose(
        kernels.gaussian_grad(x, y, m), jax.grad(kernels.gaussian)(jnp.asarray(x), y, m), rtol=1e-12, atol=1e-15
    )
    np.testing.assert_allclose(
        kernels.rbf_grad(x, y, m, 0.3), jax.grad(kernels.rbf)(jnp.asarray(x), y, m, 0.3), rtol=1e-12, atol=1e-15
    )
    s, si, a, ai = X[2], Y[3], X[3, :2], Y[4, :2]
    ma = np.array([1.5, 0.25])
    got = kernels.product_grad(s, si, a, ai, m, ma)
    want = jax.grad(kernels.product, argnums=(0, 2))(jnp.asarray(s), si, jnp.asarray(a), ai, m, ma)
    for g, w in zip(got, want, strict=True):
        np.testing.assert_allclose(g, w, rtol=1e-12, atol=1e-15)


def test_full_metric_uses_symmetric_part(x64):
    skew = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    # q is unchanged by a skew part; the check only rejects concrete non-symmetric metrics
    f = jax.jit(lambda m: kernels.gaussian_grad(jnp.asarray(X[0]), Y[0], m))
    np.testing.assert_allclose(f(FULL + skew), kernels.gaussian_grad(X[0], Y[0], FULL), rtol=1e-12)


@pytest.mark.parametrize("kind", METRICS)
def test_matrices_equal_pairwise(x64, kind):
    m = METRICS[kind]
    pairs = np.array([[_quad(x, y, m) for y in Y] for x in X])
    np.testing.assert_allclose(kernels.sq_dist_matrix(X, Y, m), pairs, rtol=1e-11, atol=1e-13)
    np.testing.assert_allclose(kernels.gaussian_matrix(X, Y, m), np.exp(-pairs), rtol=1e-11)
    np.testing.assert_allclose(kernels.rbf_matrix(X, Y, m, 0.5), 0.5 * np.exp(-0.5 * pairs), rtol=1e-11)
    self_dist = np.asarray(kernels.sq_dist_matrix(X, X, m))
    assert np.all(self_dist >= 0) and np.max(np.abs(np.diagonal(self_dist))) < 1e-13
    if kind == "diag":  # the per-dimension path of d ≤ 2
        pairs2 = np.array([[_quad(x, y, m[:2]) for y in Y[:, :2]] for x in X[:, :2]])
        np.testing.assert_allclose(kernels.sq_dist_matrix(X[:, :2], Y[:, :2], m[:2]), pairs2, rtol=1e-13)


def test_matrix_float32_far_from_origin():
    """The common offset keeps float32 distances accurate for data far from the origin."""
    x = (X + 1000.0).astype(np.float32)
    y = (Y + 1000.0).astype(np.float32)
    pairs = np.array([[_quad(a, b, DIAG) for b in y.astype(np.float64)] for a in x.astype(np.float64)])
    got = kernels.sq_dist_matrix(x, y, DIAG.astype(np.float32))
    assert got.dtype == jnp.float32
    np.testing.assert_allclose(got, pairs, rtol=1e-3, atol=1e-3)


def test_matrix_does_not_form_pairwise_differences():
    n, mm = 11, 13
    for d, metric in ((4, jnp.ones(4)), (4, jnp.eye(4)), (2, jnp.ones(2))):  # expansion; direct path (d ≤ 2)
        jaxpr = jax.make_jaxpr(kernels.gaussian_matrix)(jnp.zeros((n, d)), jnp.zeros((mm, d)), metric)
        shapes = [tuple(v.aval.shape) for eqn in jaxpr.jaxpr.eqns for v in eqn.outvars]
        assert (n, mm, d) not in shapes and (n, mm) in shapes


def test_product_matrix(x64):
    s1, a1 = X[:, :2], X[:, 2:]
    s2, a2 = Y[:, :2], Y[:, 2:]
    ds, da = np.array([0.5, 2.0]), np.array([[1.0]])
    got = kernels.product_matrix(s1, a1, s2, a2, ds, da)
    np.testing.assert_allclose(got, kernels.gaussian_matrix(s1, s2, ds) * kernels.gaussian_matrix(a1, a2, da))
    # = one Gaussian over the joint input with a block-diagonal metric
    joint = np.zeros((D, D))
    joint[:2, :2], joint[2:, 2:] = np.diag(ds), da
    np.testing.assert_allclose(got, kernels.gaussian_matrix(X, Y, joint), rtol=1e-12)
    np.testing.assert_allclose(got[1, 2], kernels.product(s1[1], s2[2], a1[1], a2[2], ds, da), rtol=1e-12)


def test_jit_and_vmap():
    x = jnp.asarray(X, jnp.float32)
    k = jax.jit(jax.vmap(kernels.rbf, (0, None, None, None)))(x, x[0], jnp.ones(D), 2.0)
    assert k.shape == (7,) and k.dtype == jnp.float32
    np.testing.assert_allclose(k, kernels.rbf_matrix(x, x[:1], jnp.ones(D), 2.0)[:, 0], rtol=1e-5)


def test_bad_input():
    with pytest.raises(ValueError, match="metric"):
        kernels.gaussian(X[0], Y[0], np.ones(D + 1))
    with pytest.raises(ValueError, match="negative"):
        kernels.gaussian(X[0], Y[0], -DIAG)
    with pytest.raises(ValueError, match="symmetric"):
        kernels.rbf(X[0], Y[0], FULL + np.triu(np.ones((D, D)), 1))
    with pytest.raises(ValueError, match="symmetric positive"):
        kernels.rbf(X[0], Y[0], -FULL)
    with pytest.raises(ValueError, match="shapes"):
        kernels.gaussian(X[0], Y[0, :2], DIAG)
    with pytest.raises(ValueError, match="shapes"):
        kernels.gaussian_matrix(X, Y[:, :2], DIAG)
    with pytest.raises(ValueError, match="pair up"):
        kernels.product_matrix(X[:, :2], X[:4, 2:], Y[:, :2], Y[:, 2:], DIAG[:2], DIAG[2:])
    with pytest.raises(ValueError, match="action_metric"):
        kernels.product_grad(X[0, :2], Y[0, :2], X[0, 2:], Y[0, 2:], DIAG[:2], DIAG)
