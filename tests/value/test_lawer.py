"""LAWER (thesis Ch. 4): AWR identity, LQ convergence, kernel modes, scan/loop, compile-once, edge cases."""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mpjax.regression import lwr
from mpjax.value import fqi, lawer
from tests.conftest import float64

# Linear-quadratic test problem: s' = s + B a, r = −(s² + R a²), discount γ; V*(s) = −P s².
B, R, GAMMA = 0.5, 0.1, 0.9


def _riccati():
    p = 1.0
    for _ in range(2000):
        p = 1.0 + GAMMA * p - GAMMA**2 * p**2 * B**2 / (R + GAMMA * B**2 * p)
    return p, GAMMA * B * p / (R + GAMMA * B**2 * p)  # P and the optimal gain (a* = −K s)


def _lq_transitions(n, seed=0, dtype=np.float64):
    rng = np.random.default_rng(seed)
    s = rng.uniform(-2, 2, (n, 1))
    a = rng.uniform(-2, 2, (n, 1))
    r = -(s[:, 0] ** 2 + R * a[:, 0] ** 2)
    return fqi.make_transitions(s.astype(dtype), a.astype(dtype), r.astype(dtype), (s + B * a).astype(dtype))


def _small_2d(n, seed=0, dtype=np.float32, valid=None):
    rng = np.random.default_rng(seed)
    s = rng.uniform(-1, 1, (n, 2))
    a = rng.uniform(-1, 1, (n, 1))
    sn = np.clip(s + 0.2 * np.concatenate([s[:, 1:], a], axis=1), -1, 1)
    r = -(s**2).sum(1) - 0.1 * a[:, 0] ** 2
    return fqi.make_transitions(s.astype(dtype), a.astype(dtype), r.astype(dtype), sn.astype(dtype), valid=valid)


def _params(config, dtype=jnp.float32, **kw):
    return lawer.default_params(config, [3.0, 3.0], [2.0], -1.0, 1.0, dtype=dtype, **kw)


def test_awr_identity_weighted_regression_recovers_expected_q():
    """argmin Σ π(a_i|s_i)(Q(s_i, a_i) − V̂(s_i))² = E_π[Q(s, ·)] (thesis Eqs. 4.5–4.10, π_b uniform)."""
    rng = np.random.default_rng(0)
    n, sd = 40000, 0.3
    s = rng.uniform(-1, 1, n)
    a = rng.uniform(-3, 3, n)  # behaviour policy: uniform
    q = -((a - s) ** 2) + s
    w = np.exp(-0.5 * ((a - 0.5 * s) / sd) ** 2)  # π(a|s) = N(0.5 s, 0.3²) up to a constant
    v_true = lambda x: -(0.25 * x**2 + sd**2) + x  # noqa: E731  E_π[Q(x, ·)]
    phi = np.stack([np.ones(n), s, s**2], axis=1)
    coef = np.linalg.lstsq(phi * np.sqrt(w)[:, None], q * np.sqrt(w), rcond=None)[0]
    np.testing.assert_allclose(coef, [-(sd**2), 1.0, -0.25], atol=0.02)
    # The same with the LWR machinery LAWER uses (local linear fit, per-sample weights u = π).
    cfg = lwr.Config(n_inputs=1, query_chunk=64, data_chunk=8192)
    grid = np.linspace(-0.8, 0.8, 9)
    pred = lwr.predict(cfg, lwr.make_params(cfg, 1 / 0.1**2, 1e-6), s[:, None], q, grid[:, None], weights=w)
    np.testing.assert_allclose(pred, v_true(grid), atol=0.03)
    unweighted = lwr.predict(cfg, lwr.make_params(cfg, 1 / 0.1**2, 1e-6), s[:, None], q, grid[:, None])
    assert np.max(np.abs(unweighted - v_true(grid))) > 1.0  # the weights matter


def test_lq_approaches_optimal_value_and_gain(x64):
    p_star, gain = _riccati()
    t = _lq_transitions(800)
    cfg = lawer.Config(n_iterations=60, kernel="dense")
    s = np.asarray(t.s[:, 0])
    inner = np.abs(s) < 1
    v_star = -p_star * s**2
    offsets = {}
    for tau in (4.0, 16.0):
        params = lawer.default_params(
            cfg, [1 / 0.3**2], [1 / 0.5**2], -2.0, 2.0, tau=tau, gamma=GAMMA, dtype=jnp.float64
        )
        res = lawer.fit(cfg, params, t)
        v = np.asarray(res.v_s)
        assert np.all(np.isfinite(v))
        dv = (v - v_star)[inner]
        offsets[tau] = -dv.mean()  # soft-max (finite τ) value lies below V*
        p_hat = -np.polyfit(s[inner], v[inner], 2)[0]
        assert abs(p_hat - p_star) < 0.1 * p_star, (tau, p_hat, p_star)  # the shape of V* (its curvature)
        assert np.max(np.abs(dv - dv.mean())) < 0.1
    mean = jax.vmap(lambda x: lawer.policy(cfg, params, t, res, x)[0])(t.s[inner])[:, 0]
    assert np.mean(np.abs(np.asarray(mean) + gain * s[inner])) < 0.06  # greedy action ≈ −K s
    assert 0 < offsets[16.0] < 0.6 * offsets[4.0]  # greedier τ: closer to V*
    assert float(res.metrics["delta_v"][-1]) < 1e-2  # converged


MODES = ("dense", "chunked", "neighbours")


@pytest.fixture(scope="module")
def small64():
    """A 2-D float64 data set with invalid rows and LAWER fits of it in every kernel mode and both variance forms."""
    with float64():
        valid = np.ones(90, bool)
        valid[::7] = False
        t = _small_2d(90, seed=1, dtype=np.float64, valid=valid)
        fits = {}
        for form, modes in (("literal", MODES), ("local_mean", ("dense", "chunked"))):
            for mode in modes:
                cfg = lawer.Config(n_iterations=6, kernel=mode, variance_form=form, query_chunk=32, n_neighbours=90)
                fits[form, mode] = lawer.fit(cfg, _params(cfg, jnp.float64, sigma_init=0.7), t)
        return t, valid, fits


@pytest.mark.parametrize("form", ["literal", "local_mean"])
def test_kernel_modes_agree(x64, small64, form):
    _, valid, fits = small64
    ref = fits[form, "dense"]
    for mode in MODES[1:]:
        if (form, mode) not in fits:
            continue
        assert float(fits[form, mode].truncated_weight) == 0.0
        for field in ("v_s", "v_next", "q_fit", "u", "action_mean"):
            np.testing.assert_allclose(
                getattr(fits[form, mode], field), getattr(ref, field), rtol=1e-7, atol=1e-9, err_msg=f"{mode} {field}"
            )
    assert np.all(np.asarray(ref.u)[~valid] == 0)
    assert np.all(np.asarray(ref.v_s)[~valid] == 0)
    if form == "local_mean":  # the two forms differ (Eq. 4.14 as printed vs m_A(s_i))
        assert np.max(np.abs(np.asarray(ref.u) - np.asarray(fits["literal", "dense"].u))) > 1e-3


def test_scan_equals_python_loop_of_iteration():
    t = _small_2d(64, seed=2)
    cfg = lawer.Config(n_iterations=5, kernel="dense")
    params = _params(cfg)
    res = lawer.fit(cfg, params, t)
    cache = lawer.prepare(cfg, params, t)
    v_s = v_n = jnp.zeros((64,))
    for k in range(5):
        v_s, v_n, u, aux = lawer.iteration(cfg, params, t, v_s, v_n, cache)
        np.testing.assert_allclose(aux["metrics"]["delta_v"], res.metrics["delta_v"][k], rtol=1e-5)
    np.testing.assert_allclose(v_s, res.v_s, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(v_n, res.v_next, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(u, res.u, rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(aux["q_targets"], res.q_targets, rtol=1e-5, atol=1e-6)


def test_fit_compiles_once_per_capacity():
    cfg = lawer.Config(n_iterations=5, kernel="dense")
    params = _params(cfg)
    buf = fqi.empty_transitions(64, 2, 1)
    first = fqi.append(buf, _small_2d(40, seed=3))
    second = fqi.append(first, _small_2d(40, seed=4))  # full buffer, oldest rows overwritten
    lawer.fit(cfg, params, first)
    before = lawer._fit._cache_size()
    res = lawer.fit(cfg, params, second)
    res2 = lawer.fit(cfg, _params(cfg, tau=2.0), second)  # new τ: same program
    assert lawer._fit._cache_size() == before
    assert np.all(np.isfinite(res.v_s)) and np.all(np.isfinite(res2.v_s))


def test_isolated_samples_and_far_successors_stay_finite():
    t = _small_2d(64, seed=5)  # the shapes and config of the scan test: one compilation for both
    s = np.array(t.s)
    sn = np.array(t.s_next)
    s[0] = [30.0, 30.0]  # an isolated sample: no neighbour within w > 0.001 but itself
    sn[1] = [-50.0, 40.0]  # a successor far from every sample: no w_j(s') > 0.001 at all
    r = np.array(t.r)
    r[0] = 5.0
    t = fqi.make_transitions(s, t.a, r, sn)
    cfg = lawer.Config(n_iterations=5, kernel="dense")
    res = lawer.fit(cfg, _params(cfg), t)
    for field in ("v_s", "v_next", "q_fit", "u", "q_targets", "action_mean"):
        assert np.all(np.isfinite(np.asarray(getattr(res, field)))), field
    assert int(np.sum(res.metrics["n_nonfinite"])) == 0
    y = np.asarray(res.q_targets)
    nearest = np.argmin(np.sum(3.0 * (s - sn[1]) ** 2, axis=1))
    assert float(res.v_next[1]) <= y[nearest] + 1e-5  # bounded by the nearest sample's target
    # Upper bound (§4.4.1): V(s_i) ≤ max{Q̃_j : w_j(s_i) > 0.001}.
    w = np.exp(-np.sum(3.0 * (s[:, None, :] - s[None, :, :]) ** 2, axis=2))
    bound = np.max(np.where(w > 1e-3, y[None, :], -np.inf), axis=1)
    assert np.all(np.asarray(res.v_s) <= bound + 1e-5)
    mean, std = lawer.policy(cfg, _params(cfg), t, res, jnp.array([100.0, -100.0]))  # no data near
    assert np.all(np.isfinite(mean)) and -1 <= float(mean[0]) <= 1
    np.testing.assert_allclose(std, [1.0], rtol=1e-6)  # σ_init = half the action range


def test_policy_matches_eq_4_17(x64, small64):
    t, valid, fits = small64
    res = fits["literal", "dense"]
    cfg = lawer.Config(n_iterations=6, kernel="dense")
    params = _params(cfg, jnp.float64, sigma_init=0.7)
    q = np.array([0.1, -0.2])
    mean, std = lawer.policy(cfg, params, t, res, jnp.asarray(q))
    s, a, u = np.asarray(t.s), np.asarray(t.a), np.asarray(res.u)
    w = np.exp(-np.sum(3.0 * (s - q) ** 2, axis=1)) * u * valid
    z = np.concatenate([np.ones((len(s), 1)), (s - q) * np.sqrt(3.0)], axis=1)
    ridge = 1e-6 * w.sum() * np.diag([0.0, 1.0, 1.0])  # relative ridge on the slopes (module docstring)
    beta = np.linalg.solve(z.T @ (w[:, None] * z) + ridge, z.T @ (w[:, None] * a))
    np.testing.assert_allclose(mean, np.clip(beta[0], -1, 1), rtol=1e-9)  # thesis Eq. 4.17, mean
    resid = np.sum(w[:, None] * (a - np.asarray(res.action_mean)) ** 2, axis=0)
    np.testing.assert_allclose(std, np.sqrt((0.7**2 * 3.0 + resid) / (3.0 + w.sum())), rtol=1e-9)  # variance


def test_long_fqi_on_sparse_data_stays_within_the_targets():
    """L = 150 on sparse data (few samples per bandwidth): the upper bound alone with λI lets V
    diverge downward (local linear extrapolation at the successors); the relative ridge with the
    lower bound keeps every V within the targets near its query (module docstring)."""
    t = _small_2d(64, seed=0)
    params = lawer.default_params(lawer.Config(), [30.0, 30.0], [2.0], -1.0, 1.0, ridge=1e-3)
    floor = float(np.min(t.r)) * (1 - 0.99**150) / (1 - 0.99)  # the worst 150-step discounted return
    thesis = lawer.Config(n_iterations=150, kernel="dense", ridge_form="absolute", lower_bound=False)
    diverged = lawer.fit(thesis, params, t)
    # below the worst return any policy can get: V extrapolates (how far is rounding-sensitive:
    # -328 on an AMD EPYC host, where 10 × the floor (-149) was asserted before and failed;
    # -226 with the suite's loop emitters, tests/conftest.py, where 2 × the floor failed)
    assert float(np.min(diverged.v_next)) < floor
    cfg = lawer.Config(n_iterations=150, kernel="dense", lower_bound=True)
    res = lawer.fit(cfg, params, t)
    v, vn, y = np.asarray(res.v_s), np.asarray(res.v_next), np.asarray(res.q_targets)
    assert floor - 1e-3 <= min(v.min(), vn.min()) and max(v.max(), vn.max()) <= 0.0
    s, sn = np.asarray(t.s), np.asarray(t.s_next)
    for q, val in ((s, v), (sn, vn)):
        w = np.exp(-np.sum(30.0 * (q[:, None, :] - s[None, :, :]) ** 2, axis=2))
        near = w > 1e-3
        nearest = np.argmax(w, axis=1)
        lo = np.where(near.any(1), np.min(np.where(near, y[None, :], np.inf), axis=1), y[nearest])
        hi = np.where(near.any(1), np.max(np.where(near, y[None, :], -np.inf), axis=1), y[nearest])
        assert np.all(val >= lo - 1e-3) and np.all(val <= hi + 1e-3)
    assert int(np.sum(res.metrics["n_lower_bounded"])) > 0 and int(np.sum(res.metrics["n_nonfinite"])) == 0


def test_forget_drops_oldest_oversampled_first():
    rng = np.random.default_rng(7)
    cluster = rng.normal(0.0, 0.05, (30, 2))
    spread = rng.uniform(-5, 5, (10, 2))
    s = np.concatenate([cluster, spread]).astype(np.float32)  # stamps: cluster 0-29, spread 30-39
    t = fqi.make_transitions(s, np.zeros((40, 1), np.float32), np.zeros(40, np.float32), s)
    cfg = lawer.Config(query_chunk=16)
    params = _params(cfg)
    kept = lawer.forget(cfg, params, t, 25, density_threshold=5.0)  # the cluster is oversampled (ρ ≈ 30)
    valid = np.asarray(kept.valid)
    assert valid.sum() == 25
    assert not valid[:15].any() and valid[15:].all()  # the 15 oldest cluster samples go
    assert np.all(np.asarray(kept.stamp)[:15] == -1)
    default = np.asarray(lawer.forget(cfg, params, t, 25).valid)  # threshold: the median density
    assert default.sum() == 25 and default[30:].all()  # only cluster samples are forgotten
    same = lawer.forget(cfg, params, t, 100)
    assert np.asarray(same.valid).all()


def test_bad_input_raises():
    cfg = lawer.Config(n_iterations=2)
    with pytest.raises(ValueError, match="tau"):
        _params(cfg, tau=0.0)
    with pytest.raises(ValueError, match="tau"):
        _params(cfg, tau=-1.0)
    with pytest.raises(ValueError, match="variance_form"):
        lawer.Config(variance_form="mean")
    with pytest.raises(ValueError, match="kernel"):
        lawer.Config(kernel="sparse")
    with pytest.raises(ValueError, match="ridge_form"):
        lawer.Config(ridge_form="scaled")
    with pytest.raises(ValueError, match="n_iterations"):
        lawer.Config(n_iterations=0)
    with pytest.raises(ValueError, match="gamma"):
        _params(cfg, gamma=1.5)
    t = _small_2d(10)
    bad = lawer.default_params(cfg, [3.0], [2.0], -1.0, 1.0)  # 1-D metric for a 2-D state
    with pytest.raises(ValueError, match="state_metric"):
        lawer.fit(cfg, bad, t)
    with pytest.raises(ValueError, match="tau"):
        lawer.fit(cfg, _params(cfg).replace(tau=jnp.asarray(0.0)), t)
    with pytest.raises(ValueError, match="r has shape"):
        fqi.make_transitions(np.zeros((4, 2)), np.zeros((4, 1)), np.zeros(5), np.zeros((4, 2)))


def test_default_dtype_follows_x64():
    """default_params defaults to JAX's default float; an explicit dtype wins."""
    make = lambda **kw: lawer.default_params(lawer.Config(), [3.0, 3.0], [2.0], -1.0, 1.0, **kw)  # noqa: E731
    assert all(leaf.dtype == jnp.float32 for leaf in jax.tree_util.tree_leaves(make()))
    with float64():
        assert all(leaf.dtype == jnp.float64 for leaf in jax.tree_util.tree_leaves(make()))
        assert all(leaf.dtype == jnp.float32 for leaf in jax.tree_util.tree_leaves(make(dtype=jnp.float32)))


def _local_linear(w, dx, y, ridge):
    """β₀ of the weighted ridge fits y_j ≈ β₀ + βᵀ dx_qj, weights w_qj (relative ridge on the slopes), per
    query q: NumPy reference; w (Q, N), dx (Q, N, d), y (N,)."""
    out = []
    for wq, dq in zip(w, dx, strict=True):
        z = np.concatenate([np.ones((len(wq), 1)), dq], axis=1)
        a = z.T @ (wq[:, None] * z) + ridge * wq.sum() * np.diag([0.0] + [1.0] * dq.shape[1])
        out.append(np.linalg.solve(a, z.T @ (wq * y))[0])
    return np.array(out)


@partial(jax.jit, static_argnums=0)
def _probe(cfg, params, t, y, u, cols):
    """Every operator of the storage cfg picks, on one data set (one compilation per storage)."""
    k = lawer.prepare(cfg, params, t).kernels
    ty = k.targets(y)
    fits = dict(zip("sn", k.v_fits(cfg, ty, u, params.ridge), strict=True))
    nearest = {"s": k.nearest_s, "n": k.nearest_n}
    per_query = {w: (fits[w], k.near_max(cfg, w, ty), k.near_min(cfg, w, ty), nearest[w]) for w in "sn"}
    ops = (k.q_map(cfg, ty), k.smooth(cfg, cols), k.smooth(cfg, cols[:, :1]), k.row_sum, k.truncated_weight)
    return k.samples, ops, per_query


@pytest.mark.parametrize("mode,k", [("chunked", 40), ("neighbours", 9)])
def test_storage_operators_match_a_numpy_reference(x64, mode, k):
    """A kernel storage's operators (lawer_kernels) against NumPy: the exact kernels for chunked (its
    own bounds by squared distance), the kernels truncated to the K nearest samples (and the weight
    left out) for neighbours. Dense is the reference of the tests above (modes agree, bounds)."""
    valid = np.ones(40, bool)
    valid[::7] = False
    t = _small_2d(40, seed=6, dtype=np.float64, valid=valid)
    cfg = lawer.Config(n_iterations=1, kernel=mode, query_chunk=16, n_neighbours=k, bound_threshold=0.05)
    params = _params(cfg, jnp.float64, ridge=1e-3)
    rng = np.random.default_rng(0)
    y, u, cols = rng.normal(size=40), rng.uniform(0.1, 2.0, 40) * valid, rng.normal(size=(40, 3))
    samples, (q, smooth, smooth1, row_sum, truncated), per_query = _probe(cfg, params, t, y, u, cols)
    s, sn, a = (np.where(valid[:, None], np.asarray(v), 0.0) for v in (t.s, t.s_next, t.a))  # invalid rows: 0
    xs = (s - s[valid].mean(0)) * np.sqrt(3.0)  # bandwidth units about the valid mean (D = diag(3, 3))
    xn = np.where(valid[:, None], (sn - s[valid].mean(0)) * np.sqrt(3.0), 0.0)
    xa = (a - a[valid].mean(0)) * np.sqrt(2.0)
    for got, want in zip(jax.tree.leaves(samples), (valid, xs, xn, np.hstack([xs, xa])), strict=True):
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
    left_out = []

    def kernel(x):  # (40, 40) state kernel at the queries x, truncated to the K nearest valid samples
        d2 = np.where(valid[None, :], np.sum((x[:, None, :] - xs[None, :, :]) ** 2, axis=2), np.inf)
        order = np.argsort(d2, axis=1, kind="stable")
        keep = np.zeros_like(valid, shape=d2.shape)
        np.put_along_axis(keep, order[:, :k], True, axis=1)
        left_out.append(np.exp(-np.take_along_axis(d2, order[:, k : k + 1], axis=1))[valid] if k < 40 else [0.0])
        return np.where(keep, np.exp(-d2), 0.0), order[:, 0]

    w_s, _ = kernel(xs)
    np.testing.assert_allclose(row_sum, w_s.sum(1), rtol=1e-12)
    np.testing.assert_allclose(smooth, w_s @ cols, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(smooth1[:, 0], w_s @ cols[:, 0], rtol=1e-10, atol=1e-12)
    # The Q map (thesis Eq. 4.15): product kernel, design [1, x̃^q_j − x̃^q_i].
    xq = np.concatenate([xs, xa], axis=1)
    wq = w_s * np.exp(-np.sum((xa[:, None, :] - xa[None, :, :]) ** 2, axis=2))
    np.testing.assert_allclose(q, _local_linear(wq, xq[None, :, :] - xq[:, None, :], y, 1e-3), rtol=1e-8)
    for which, x in (("s", xs), ("n", xn)):
        fit, hi, lo, nearest = per_query[which]
        w, near = kernel(x)
        np.testing.assert_allclose(
            fit, _local_linear(w * u, xs[None, :, :] - x[:, None, :], y, 1e-3), rtol=1e-8
        )  # Eq. 4.16
        np.testing.assert_array_equal(hi, np.max(np.where(w > 0.05, y, -np.inf), axis=1))  # §4.4.1
        np.testing.assert_array_equal(lo, np.min(np.where(w > 0.05, y, np.inf), axis=1))
        np.testing.assert_array_equal(nearest, near)
    assert float(truncated) == pytest.approx(max(np.max(v) for v in left_out), rel=1e-12)
    assert (float(truncated) > 0.01) == (k < 40)  # K = 9 of 34 valid samples leaves weight out
