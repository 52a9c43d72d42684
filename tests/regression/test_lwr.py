"""LWR: lstsq reference (float64), Jacobians, weights, chunking, FIFO buffer, NaN masking, bad input."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mpjax.regression import lwr

D, K = 3, 2
METRIC = np.array([1.5, 0.7, 2.5])
FULL_METRIC = np.array([[1.5, 0.3, 0.0], [0.3, 0.7, -0.2], [0.0, -0.2, 2.5]])
# one chunked configuration and one data shape for most tests, so that the jit cache is shared
CONFIG = lwr.Config(n_inputs=D, query_chunk=5, data_chunk=16)
N, M = 60, 17


def _data(n=60, m=17, d=D, k=K, seed=0):
    rng = np.random.default_rng(seed)
    x = rng.uniform(-1.0, 1.0, size=(n, d))
    y = np.stack([np.sin(2.0 * x[:, 0]) + x[:, 1] * x[:, -1], np.cos(x.sum(axis=1))], axis=1)[:, :k]
    q = rng.uniform(-1.0, 1.0, size=(m, d))
    w = rng.uniform(0.1, 2.0, size=(n,))
    return x, y, q, w


def _reference(x, y, q, metric, ridge, weights=None, model="linear", centering="query"):
    """Per-query weighted least squares by numpy.linalg.lstsq: sqrt-weighted rows + ridge rows."""
    n, d = x.shape
    u = np.ones(n) if weights is None else weights
    values, slopes = [], []
    for qq in q:
        delta = x - qq
        quad = np.einsum("ni,ij,nj->n", delta, metric, delta) if metric.ndim == 2 else (delta**2 * metric).sum(1)
        w = u * np.exp(-quad)
        if model == "linear":
            design = np.concatenate([np.ones((n, 1)), x - (qq if centering == "query" else 0.0)], axis=1)
        else:
            design = np.ones((n, 1))
        p = design.shape[1]
        a = np.concatenate([np.sqrt(w)[:, None] * design, np.sqrt(ridge) * np.eye(p)])
        b = np.concatenate([np.sqrt(w)[:, None] * y, np.zeros((p, y.shape[1]))])
        beta = np.linalg.lstsq(a, b, rcond=None)[0]
        feature = np.concatenate([[1.0], qq if centering == "origin" else np.zeros(d)])[:p]
        values.append(feature @ beta)
        slopes.append(beta[1:].T if model == "linear" else np.zeros((y.shape[1], d)))
    return np.array(values), np.array(slopes)


@pytest.mark.parametrize(
    "metric, centering, weighted, ridge",
    [
        ("diag", "query", False, 1e-3),
        ("diag", "query", True, 1e-3),
        ("full", "query", True, 1e-2),
        ("diag", "origin", True, 1e-2),
        ("diag", "query", True, 0.0),
    ],
)
def test_linear_matches_lstsq(x64, metric, centering, weighted, ridge):
    x, y, q, w = _data()
    m = METRIC if metric == "diag" else FULL_METRIC
    config = CONFIG.replace(centering=centering)
    params = lwr.make_params(config, m, ridge)
    weights = w if weighted else None
    got = lwr.fit(config, params, x, y, q, weights)
    value, slope = _reference(x, y, q, m, ridge, weights, centering=centering)
    assert got.value.dtype == jnp.float64 and got.value.shape == (17, K) and got.jacobian.shape == (17, K, D)
    np.testing.assert_allclose(got.value, value, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(got.jacobian, slope, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(lwr.predict(config, params, x, y, q, weights), value, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(lwr.jacobian(config, params, x, y, q, weights), slope, rtol=1e-9, atol=1e-9)


def test_lapack_path_for_large_systems(x64, monkeypatch):
    """d + 1 > UNROLL_MAX solves with LAPACK's Cholesky (forced here on a new shape to retrace)."""
    monkeypatch.setattr(lwr, "UNROLL_MAX", 2)
    x, y, q, w = _data()
    params = lwr.make_params(CONFIG, METRIC, 1e-3)
    got = lwr.fit(CONFIG, params, x, y, q[:7], w)
    value, slope = _reference(x, y, q[:7], METRIC, 1e-3, w)
    np.testing.assert_allclose(got.value, value, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(got.jacobian, slope, rtol=1e-9, atol=1e-9)


def test_constant_model_matches_lstsq(x64):
    x, y, q, w = _data()
    config = CONFIG.replace(model="constant")
    params = lwr.make_params(config, METRIC, 1e-2)
    got = lwr.fit(config, params, x, y, q, w)
    value, _ = _reference(x, y, q, METRIC, 1e-2, w, model="constant")
    np.testing.assert_allclose(got.value, value, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(got.jacobian, np.zeros((17, K, D)))


def test_single_query_and_vector_targets(x64):
    x, y, q, _ = _data()
    config = CONFIG
    params = lwr.make_params(config, METRIC, 1e-3)
    full = lwr.fit(config, params, x, y, q)
    one = lwr.fit(config, params, x, y[:, 1], q[4])
    assert one.value.shape == () and one.jacobian.shape == (D,) and one.weight_sum.shape == ()
    np.testing.assert_allclose(one.value, full.value[4, 1], rtol=1e-12)
    np.testing.assert_allclose(one.jacobian, full.jacobian[4, 1], rtol=1e-10, atol=1e-12)
    w = np.exp(-((x - q[4]) ** 2 * METRIC).sum(1))
    np.testing.assert_allclose(one.weight_sum, w.sum(), rtol=1e-12)


def test_full_jacobian_is_derivative_of_prediction(x64):
    """full_jacobian == central finite differences of predict; the local slope differs from it."""
    x, y, q, w = _data()
    config = CONFIG
    params = lwr.make_params(config, METRIC, 1e-3)
    full = lwr.full_jacobian(config, params, x, y, q, w)
    eps = 1e-6
    fd = np.stack(
        [
            (lwr.predict(config, params, x, y, q + eps * e, w) - lwr.predict(config, params, x, y, q - eps * e, w))
            / (2 * eps)
            for e in np.eye(D)
        ],
        axis=-1,
    )
    assert full.shape == (M, K, D)
    np.testing.assert_allclose(full, fd, rtol=1e-6, atol=1e-7)
    slope = lwr.jacobian(config, params, x, y, q, w)
    assert np.max(np.abs(slope - full)) > 1e-2  # curved data: the two Jacobians are different things
    nw = CONFIG.replace(model="constant")
    e0 = eps * np.eye(D)[0]
    fd_nw = (lwr.predict(nw, params, x, y, q + e0, w) - lwr.predict(nw, params, x, y, q - e0, w)) / (2 * eps)
    np.testing.assert_allclose(lwr.full_jacobian(nw, params, x, y, q, w)[..., 0], fd_nw, rtol=1e-6, atol=1e-7)


def test_both_jacobians_recover_a_linear_map(x64):
    x, _, q, w = _data()
    rng = np.random.default_rng(3)
    a, c = rng.normal(size=(K, D)), rng.normal(size=(K,))
    y = x @ a.T + c[None, :]
    params = lwr.make_params(CONFIG, METRIC, 0.0)
    expected = np.broadcast_to(a, (M, K, D))
    np.testing.assert_allclose(lwr.jacobian(CONFIG, params, x, y, q, w), expected, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(lwr.full_jacobian(CONFIG, params, x, y, q, w), expected, rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(lwr.predict(CONFIG, params, x, y, q, w), q @ a.T + c[None, :], rtol=1e-9, atol=1e-9)


def test_uniform_weights_equal_unweighted(x64):
    x, y, q, _ = _data()
    config = CONFIG
    params = lwr.make_params(config, METRIC, 1e-2)
    plain = lwr.fit(config, params, x, y, q)
    ones = lwr.fit(config, params, x, y, q, np.ones(N))
    np.testing.assert_allclose(ones.value, plain.value, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(ones.jacobian, plain.jacobian, rtol=1e-12, atol=1e-12)
    # a constant weight c only rescales the ridge: weights c·1 with λ equal weights 1 with λ/c
    scaled = lwr.fit(config, params, x, y, q, np.full(N, 4.0))
    rescaled = lwr.fit(config, lwr.make_params(config, METRIC, 1e-2 / 4.0), x, y, q)
    np.testing.assert_allclose(scaled.value, rescaled.value, rtol=1e-11, atol=1e-12)


def test_centering_only_matters_through_the_ridge(x64):
    x, y, q, w = _data()
    params = lwr.make_params(CONFIG, METRIC, 0.0)
    centred = lwr.fit(CONFIG, params, x, y, q, w)
    origin = lwr.fit(CONFIG.replace(centering="origin"), params, x, y, q, w)
    np.testing.assert_allclose(origin.value, centred.value, rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(origin.jacobian, centred.jacobian, rtol=1e-8, atol=1e-9)


def test_gradient_with_respect_to_params(x64):
    """Params are differentiable (bandwidth/ridge tuning): reverse mode == central differences."""
    x, y, q, w = _data()
    dense = CONFIG.replace(query_chunk=1000, data_chunk=1000)  # one chunk each: the smaller graph

    def loss(metric, ridge):
        return jnp.sum(lwr.predict(dense, lwr.Params(metric=metric, ridge=ridge), x, y, q, w) ** 2)

    metric, ridge = jnp.asarray(METRIC), jnp.asarray(1e-2)
    g_metric, g_ridge = jax.grad(loss, argnums=(0, 1))(metric, ridge)
    eps = 1e-6
    fd = [(loss(metric + eps * e, ridge) - loss(metric - eps * e, ridge)) / (2 * eps) for e in np.eye(D)]
    np.testing.assert_allclose(g_metric, fd, rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(g_ridge, (loss(metric, ridge + eps) - loss(metric, ridge - eps)) / (2 * eps), rtol=1e-6)


@pytest.mark.parametrize("model", lwr.MODELS)
def test_chunked_equals_dense(x64, model):
    x, y, q, w = _data()
    dense = CONFIG.replace(model=model, query_chunk=1000, data_chunk=1000)
    chunked = dense.replace(query_chunk=5, data_chunk=16)  # neither divides N = 60 or M = 17
    params = lwr.make_params(dense, METRIC, 1e-3)
    a = lwr.fit(dense, params, x, y, q, w)
    b = lwr.fit(chunked, params, x, y, q, w)
    for got, ref in zip(jax.tree.leaves(b), jax.tree.leaves(a), strict=True):
        np.testing.assert_allclose(got, ref, rtol=1e-11, atol=1e-12)
    if model == "linear":  # the constant model's full Jacobian is checked chunked against differences
        np.testing.assert_allclose(
            lwr.full_jacobian(chunked, params, x, y, q, w),
            lwr.full_jacobian(dense, params, x, y, q, w),
            rtol=1e-10,
            atol=1e-11,
        )


def test_float32_close_to_float64():
    x, y, q, w = _data()
    config = CONFIG
    with jax.enable_x64(True):
        ref = lwr.fit(config, lwr.make_params(config, METRIC, 1e-3), x, y, q, w)
    f32 = [v.astype(np.float32) for v in (x, y, q, w)]
    got = lwr.fit(config, lwr.make_params(config, METRIC.astype(np.float32), 1e-3), *f32[:3], f32[3])
    assert got.value.dtype == jnp.float32
    np.testing.assert_allclose(got.value, ref.value, rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(got.jacobian, ref.jacobian, rtol=1e-3, atol=1e-3)


def test_vmap_over_data_sets_equals_loop():
    x, y, q, w = (v.astype(np.float32) for v in _data())
    params = lwr.make_params(CONFIG, METRIC.astype(np.float32), 1e-3)
    ys = np.stack([y, np.cos(3.0 * y)])
    batched = jax.vmap(lambda yy: lwr.predict(CONFIG, params, x, yy, q, w))(ys)
    for i in range(2):
        np.testing.assert_allclose(batched[i], lwr.predict(CONFIG, params, x, ys[i], q, w), rtol=1e-5, atol=1e-6)


# ---------------------------------------------------------------------------------------------
# NaN masking and far queries


def test_nan_in_masked_samples_does_not_poison(x64):
    x, y, q, w = _data()
    config = CONFIG
    params = lwr.make_params(config, METRIC, 1e-3)
    ref = lwr.fit(config, params, x[:50], y[:50], q, w[:50])
    xb, yb, wb = x.copy(), y.copy(), w.copy()
    wb[50:] = 0.0
    yb[50:53] = np.nan  # NaN targets of zero-weight samples
    xb[53:56] = np.inf  # non-finite inputs of zero-weight samples
    wb[56] = np.nan  # a NaN weight marks a sample missing
    got = lwr.fit(config, params, xb, yb, q, wb)
    for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(ref), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-13)
    # a NaN query spoils its own row only (the chunk of 5 shares the moment expansion point)
    qn = q.copy()
    qn[2, 1] = np.nan
    out = lwr.fit(config, params, x[:50], y[:50], qn, w[:50])
    assert np.all(np.isnan(out.value[2]))
    rows = np.arange(M) != 2
    np.testing.assert_allclose(out.value[rows], ref.value[rows], rtol=1e-11, atol=1e-12)


def test_far_query_is_finite_with_ridge(x64):
    x, y, q, w = _data()
    far = q.copy()
    far[3] = 1e3
    out = lwr.fit(CONFIG, lwr.make_params(CONFIG, METRIC, 1e-6), x, y, far, w)
    np.testing.assert_array_equal(out.value[3], np.zeros(K))
    np.testing.assert_array_equal(out.weight_sum[3], 0.0)
    no_ridge = lwr.fit(CONFIG, lwr.make_params(CONFIG, METRIC, 0.0), x, y, far, w)
    rows = np.arange(M) != 3
    assert np.all(np.isfinite(no_ridge.value[rows])) and not np.any(np.isfinite(no_ridge.value[3]))


# ---------------------------------------------------------------------------------------------
# FIFO buffer


def test_buffer_overwrites_oldest():
    buf = lwr.init_buffer(5, 2, 1)
    for i in range(7):
        buf = lwr.add(buf, jnp.array([i, -i], jnp.float32), jnp.array([10.0 * i]), weight=float(i + 1))
    assert int(buf.count) == 5 and int(buf.pointer) == 2
    np.testing.assert_array_equal(buf.x[:, 0], [5, 6, 2, 3, 4])
    np.testing.assert_array_equal(buf.y[:, 0], [50, 60, 20, 30, 40])
    np.testing.assert_array_equal(buf.weight, [6, 7, 3, 4, 5])
    # a batch equals the same samples added one at a time, with a mask and more rows than slots
    xs = np.arange(16, dtype=np.float32).reshape(8, 2)
    ys = np.arange(8, dtype=np.float32).reshape(8, 1)
    mask = np.array([1, 1, 0, 1, 1, 1, 1, 1], bool)
    batch = lwr.add_batch(buf, xs, ys, mask=mask)
    seq = buf
    for i in np.flatnonzero(mask):
        seq = lwr.add(seq, xs[i], ys[i])
    for a, b in zip(jax.tree.leaves(batch), jax.tree.leaves(seq), strict=True):
        np.testing.assert_array_equal(a, b)
    assert int(batch.count) == 5 and int(batch.pointer) == (2 + 7) % 5


def test_buffer_fit_equals_plain_data_and_ignores_empty_slots(x64):
    x, y, q, w = _data(n=N + 10)
    config = CONFIG
    params = lwr.make_params(config, METRIC, 1e-3)
    buf = lwr.add_batch(lwr.init_buffer(N, D, K, jnp.float64), x[:50], y[:50], w[:50])
    buf = buf.replace(y=buf.y.at[50:].set(jnp.nan), x=buf.x.at[55:].set(jnp.inf))  # junk in empty slots
    got = lwr.fit_buffer(config, params, buf, q)
    ref = lwr.fit(config, params, x[:50], y[:50], q, w[:50])
    for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(ref), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-13)
    # after wrapping around, the buffer holds the last N samples
    full = lwr.add_batch(buf, x[50:], y[50:], w[50:])
    np.testing.assert_allclose(
        lwr.predict_buffer(config, params, full, q), lwr.predict(config, params, x[10:], y[10:], q, w[10:]), rtol=1e-11
    )


def test_buffer_is_jittable_without_recompiles():
    traces = {"add": 0, "fit": 0}
    config = lwr.Config(n_inputs=2, query_chunk=4, data_chunk=4)
    params = lwr.default_params(config, bandwidth=0.5)

    def add(buf, x, y):
        traces["add"] += 1
        return lwr.add(buf, x, y)

    def predict(buf, q):
        traces["fit"] += 1
        return lwr.predict_buffer(config, params, buf, q)

    add, predict = jax.jit(add), jax.jit(predict)
    buf = lwr.init_buffer(6, 2, 1)
    q = jnp.zeros((3, 2))
    for i in range(9):
        buf = add(buf, jnp.array([0.1 * i, 0.0]), jnp.array([float(i)]))
        assert np.all(np.isfinite(predict(buf, q)))
    assert traces == {"add": 1, "fit": 1}


# ---------------------------------------------------------------------------------------------
# Bad input


def test_bad_input_raises():
    x, y, q, w = _data()
    config = CONFIG
    params = lwr.make_params(config, METRIC, 1e-3)
    with pytest.raises(ValueError, match="queries"):
        lwr.fit(config, params, x, y, q[:, :2])
    with pytest.raises(ValueError, match=r"x has shape \(60, 2\); expected \(N, 3\)"):
        lwr.fit(config, params, x[:, :2], y, q)
    with pytest.raises(ValueError, match="y has shape"):
        lwr.fit(config, params, x, y[:5], q)
    with pytest.raises(ValueError, match="weights has shape"):
        lwr.fit(config, params, x, y, q, w[:5])
    with pytest.raises(ValueError, match="negative"):
        lwr.fit(config, params, x, y, q, -w)
    with pytest.raises(ValueError, match="ridge"):
        lwr.make_params(config, METRIC, -1e-3)
    with pytest.raises(ValueError, match="metric"):
        lwr.make_params(config, np.array([1.0, 0.0, 1.0]))
    with pytest.raises(ValueError, match="metric"):
        lwr.make_params(config, np.array([1.0, -2.0, 1.0]))
    with pytest.raises(ValueError, match="positive definite"):
        lwr.make_params(config, np.diag([1.0, -1.0, 1.0]))
    with pytest.raises(ValueError, match="metric has shape"):
        lwr.make_params(config, np.ones(2))
    with pytest.raises(ValueError, match="model"):
        lwr.Config(n_inputs=D, model="quadratic")
    with pytest.raises(ValueError, match="query_chunk"):
        lwr.Config(n_inputs=D, query_chunk=0)
    buf = lwr.init_buffer(4, D, K)
    with pytest.raises(ValueError, match="x has shape"):
        lwr.add_batch(buf, x[:3, :2], y[:3])
    with pytest.raises(ValueError, match="y has shape"):
        lwr.add(buf, x[0], y[0, :1])
    with pytest.raises(ValueError, match="bandwidth"):
        lwr.default_params(config, bandwidth=0.0)
    with pytest.raises(ValueError, match="capacity"):
        lwr.init_buffer(0, D, K)
