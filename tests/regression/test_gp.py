"""Exact GPs: scikit-learn and NumPy references, gradients, rank-one append, fitting, degenerate data, vmap, errors."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

from mpjax.regression import gp

D, N, CAP = 2, 30, 40
CONFIG = gp.Config(n_dims=D, capacity=CAP)
REFACTOR = CONFIG.replace(update="refactor")
RNG = np.random.default_rng(1)
X = RNG.uniform(-2.0, 2.0, size=(N, D))
T = np.sin(1.5 * X[:, 0]) + 0.3 * X[:, 1] + 0.05 * RNG.normal(size=N)
XQ = RNG.uniform(-2.5, 2.5, size=(9, D))
HYPER = dict(signal_var=0.5625, lengthscale=np.array([0.7, 1.3]), noise_var=1e-2)

condition = jax.jit(gp.condition, static_argnums=0)
add = jax.jit(gp.add, static_argnums=0)
predict = jax.jit(gp.predict, static_argnames="include_noise")
posterior = jax.jit(gp.posterior)
ucb = jax.jit(gp.ucb)


def _params(**changes):
    return gp.make_params(D, **(HYPER | changes))


def _sklearn(white: bool):
    kernel = ConstantKernel(HYPER["signal_var"], "fixed") * RBF(HYPER["lengthscale"], "fixed")
    if white:  # noise inside the kernel: sklearn's std then includes it
        kernel = kernel + WhiteKernel(HYPER["noise_var"], "fixed")
        return GaussianProcessRegressor(kernel, alpha=0.0, optimizer=None).fit(X, T)
    return GaussianProcessRegressor(kernel, alpha=HYPER["noise_var"], optimizer=None).fit(X, T)


def test_matches_sklearn(x64):
    state = condition(CONFIG, _params(), X, T)  # capacity 40 > n = 30: masking is exercised
    assert int(state.count) == N and float(state.jitter) == 0.0
    for white in (False, True):
        ref = _sklearn(white)
        mean_ref, std_ref = ref.predict(XQ, return_std=True)
        mean, var = predict(state, XQ, include_noise=white)
        np.testing.assert_allclose(mean, mean_ref, rtol=0, atol=1e-10)
        np.testing.assert_allclose(np.sqrt(var), std_ref, rtol=0, atol=1e-10)
        np.testing.assert_allclose(gp.log_marginal_likelihood(state), ref.log_marginal_likelihood_value_, rtol=1e-12)
        np.testing.assert_allclose(
            gp.log_marginal_likelihood(state), ref.log_marginal_likelihood(ref.kernel_.theta), rtol=1e-12
        )
    post = jax.vmap(posterior, (None, 0))(state, XQ)
    mean, var = predict(state, XQ)
    np.testing.assert_allclose(post.mean, mean, rtol=1e-12)
    np.testing.assert_allclose(post.var, var, rtol=1e-10, atol=1e-14)


def _dense_reference(x, t, params, jitter=0.0):
    """log p(t | X) and the posterior mean at XQ from a dense NumPy solve of C + ε I (float64)."""
    sv, nv, ls = (np.asarray(v, np.float64) for v in (params.signal_var, params.noise_var, params.lengthscale))

    def k(a, b):
        return sv * np.exp(-0.5 * (((a[:, None, :] - b[None, :, :]) / ls) ** 2).sum(-1))

    c = k(x, x) + (nv + jitter) * np.eye(len(x))
    alpha = np.linalg.solve(c, t)
    lml = -0.5 * t @ alpha - 0.5 * np.linalg.slogdet(c)[1] - 0.5 * len(x) * np.log(2 * np.pi)
    return lml, k(XQ, x) @ alpha


@jax.jit
def _fused(params, x, t, xq):
    # condition + evidence + predictions in one call: the factor stays inside (CPU: column-major)
    state = gp.condition(CONFIG, params, x, t)
    return gp.log_marginal_likelihood(state), gp.predict(state, xq), state.jitter


def test_fused_call_matches_dense_reference(x64):
    lml, (mean, var), jitter = _fused(_params(), X, T, XQ)
    lml_ref, mean_ref = _dense_reference(X, T, _params())
    assert float(jitter) == 0.0
    np.testing.assert_allclose(lml, lml_ref, rtol=1e-12)
    np.testing.assert_allclose(mean, mean_ref, rtol=0, atol=1e-10)
    np.testing.assert_allclose(var, predict(condition(CONFIG, _params(), X, T), XQ)[1], rtol=1e-10, atol=1e-14)
    # a singular covariance (duplicated inputs, no noise; the same shapes, so no recompile): the
    # ladder's jitter, and the evidence and mean of C + ε I for that very ε
    xd, td = np.concatenate([X[: N // 2], X[: N // 2]]), np.concatenate([T[: N // 2], T[: N // 2] + 0.1])
    params = _params(noise_var=0.0)
    lml, (mean, var), jitter = _fused(params, xd, td, XQ)
    assert float(jitter) > 0.0 and bool(jnp.all(jnp.isfinite(var)))
    lml_ref, mean_ref = _dense_reference(xd, td, params, float(jitter))
    np.testing.assert_allclose(lml, lml_ref, rtol=1e-6)
    np.testing.assert_allclose(mean, mean_ref, rtol=0, atol=1e-6)


def test_constant_mean_and_prior(x64):
    shifted = condition(CONFIG, _params(mean=2.0), X, T + 2.0)
    base = condition(CONFIG, _params(), X, T)
    np.testing.assert_allclose(predict(shifted, XQ)[0], predict(base, XQ)[0] + 2.0, rtol=1e-12)
    np.testing.assert_allclose(predict(shifted, XQ)[1], predict(base, XQ)[1], rtol=1e-12)
    empty = gp.init(CONFIG, _params(mean=0.5))
    mean, var = predict(empty, XQ)
    np.testing.assert_allclose(mean, 0.5)
    np.testing.assert_allclose(var, HYPER["signal_var"])
    assert float(gp.log_marginal_likelihood(empty)) == 0.0


def test_gradients_equal_finite_differences(x64):
    state = condition(CONFIG, _params(), X, T)
    h = 1e-6
    eye = np.eye(D)
    for x in XQ[:3]:
        post = posterior(state, x)
        mean_p, var_p = predict(state, x[None] + h * eye)
        mean_m, var_m = predict(state, x[None] - h * eye)
        np.testing.assert_allclose(post.grad_mean, (mean_p - mean_m) / (2 * h), rtol=1e-6, atol=1e-8)
        np.testing.assert_allclose(post.grad_var, (var_p - var_m) / (2 * h), rtol=1e-6, atol=1e-8)
        std_fd = (np.sqrt(var_p) - np.sqrt(var_m)) / (2 * h)
        np.testing.assert_allclose(post.grad_std, std_fd, rtol=1e-6, atol=1e-8)
        value, grad = ucb(state, x, 2.0)
        np.testing.assert_allclose(value, post.mean + 2.0 * post.std, rtol=1e-12)
        np.testing.assert_allclose(grad, post.grad_mean + 2.0 * post.grad_std, rtol=1e-12)

    # log marginal likelihood w.r.t. the hyperparameters, through the jittered Cholesky's JVP
    @jax.jit
    def lml(p):
        return gp.log_marginal_likelihood(gp.condition(CONFIG, p, X, T))

    params = _params(mean=0.1)
    grad = jax.grad(lml)(params)
    for name in ("signal_var", "noise_var", "mean"):
        value = getattr(params, name)
        fd = (float(lml(params.replace(**{name: value + h}))) - float(lml(params.replace(**{name: value - h})))) / (
            2 * h
        )
        np.testing.assert_allclose(getattr(grad, name), fd, rtol=1e-5)
    for i in range(D):
        step = h * eye[i]
        fd = (
            float(lml(params.replace(lengthscale=params.lengthscale + step)))
            - float(lml(params.replace(lengthscale=params.lengthscale - step)))
        ) / (2 * h)
        np.testing.assert_allclose(grad.lengthscale[i], fd, rtol=1e-5)


def test_rank_one_append_equals_refit(x64):
    ref = condition(CONFIG, _params(), X, T)
    for config in (CONFIG, REFACTOR):
        state = condition(CONFIG, _params(), X[:10], T[:10])  # condition ignores config.update
        for i in range(10, N):
            state = add(config, state, X[i], T[i])
        assert int(state.count) == N
        np.testing.assert_allclose(state.chol, ref.chol, atol=1e-12)
        np.testing.assert_allclose(state.alpha, ref.alpha, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(gp.log_marginal_likelihood(state), gp.log_marginal_likelihood(ref), rtol=1e-12)
        np.testing.assert_allclose(predict(state, XQ)[0], predict(ref, XQ)[0], atol=1e-10)
        np.testing.assert_allclose(predict(state, XQ)[1], predict(ref, XQ)[1], atol=1e-12)
    assert add._cache_size() == 2  # one compile per method, none per added point

    # the same inside one scan, starting from an empty state
    def scan_adds(state, xs, ts):
        return jax.lax.scan(lambda s, xt: (gp.add(CONFIG, s, *xt), None), state, (xs, ts))[0]

    state = jax.jit(scan_adds)(gp.init(CONFIG, _params()), X, T)
    np.testing.assert_allclose(predict(state, XQ)[0], predict(ref, XQ)[0], atol=1e-10)


def test_full_state_inside_jit_ignores_points(x64):
    config = gp.Config(n_dims=D, capacity=N)
    state = condition(config, _params(), X, T)
    same = jax.jit(gp.add, static_argnums=0)(config, state, XQ[0], jnp.asarray(1.0))
    for a, b in zip(jax.tree_util.tree_leaves(same), jax.tree_util.tree_leaves(state), strict=True):
        np.testing.assert_array_equal(a, b)


def test_fit_lbfgs_reaches_sklearn_optimum(x64):
    # scikit-learn's L-BFGS-B from the same start, in the same log-parameters and bounds
    bounds = (1e-5, 1e5)
    start = _params(signal_var=1.0, lengthscale=np.ones(D), noise_var=0.1)
    kernel = ConstantKernel(1.0, bounds) * RBF(np.ones(D), bounds) + WhiteKernel(0.1, bounds)
    ref = GaussianProcessRegressor(kernel, alpha=0.0, n_restarts_optimizer=0).fit(X, T)
    fit_config = gp.FitConfig(signal_var_bounds=bounds, lengthscale_bounds=bounds, noise_var_bounds=bounds)
    assert fit_config.method == "lbfgs"  # the default
    fitted, metrics = jax.jit(gp.fit, static_argnums=(0, 1))(CONFIG, fit_config, condition(CONFIG, start, X, T))
    assert bool(metrics["converged"]) and 0 < int(metrics["iterations"]) < fit_config.steps
    np.testing.assert_allclose(metrics["lml_best"], ref.log_marginal_likelihood_value_, rtol=1e-6)
    np.testing.assert_allclose(gp.log_marginal_likelihood(fitted), metrics["lml_best"], rtol=1e-12)
    np.testing.assert_allclose(metrics["lml_init"], gp.log_marginal_likelihood(condition(CONFIG, start, X, T)))
    trace = np.asarray(metrics["lml"])
    assert np.all(np.isfinite(trace[: int(metrics["iterations"])])) and np.all(
        np.isnan(trace[int(metrics["iterations"]) :])
    )
    theta = ref.kernel_.get_params()
    np.testing.assert_allclose(fitted.params.signal_var, theta["k1__k1__constant_value"], rtol=1e-3)
    np.testing.assert_allclose(fitted.params.lengthscale, theta["k1__k2__length_scale"], rtol=1e-3)
    np.testing.assert_allclose(fitted.params.noise_var, theta["k2__noise_level"], rtol=1e-3)


def test_fit_adam_recovers_length_scale(x64):
    rng = np.random.default_rng(3)
    x = rng.uniform(-3.0, 3.0, size=(CAP, D))
    true = _params(signal_var=1.0, lengthscale=np.array([0.6, 4.0]), noise_var=1e-3)
    cov = np.asarray(gp._covariance(true, jnp.asarray(x), jnp.ones(CAP, bool)))
    t = np.linalg.cholesky(cov) @ rng.normal(size=CAP)
    start = condition(CONFIG, _params(signal_var=0.5, lengthscale=np.array([1.5, 1.5]), noise_var=0.05), x, t)
    fit_config = gp.FitConfig(method="adam", steps=80, learning_rate=0.1, noise_var_bounds=(1e-4, 1.0))
    fitted, metrics = jax.jit(gp.fit, static_argnums=(0, 1))(CONFIG, fit_config, start)
    assert metrics["lml"].shape == (80,) and int(metrics["iterations"]) == 80
    lml0, lml1 = float(gp.log_marginal_likelihood(start)), float(gp.log_marginal_likelihood(fitted))
    np.testing.assert_allclose(metrics["lml_init"], lml0, rtol=1e-10)
    np.testing.assert_allclose(metrics["lml_best"], lml1, rtol=1e-10)
    assert lml1 > lml0 + 5.0
    ls = np.asarray(fitted.params.lengthscale)
    assert 0.6 / 1.6 < ls[0] < 0.6 * 1.6 and ls[1] > 2.0, ls
    assert 1e-4 * (1 - 1e-9) <= float(fitted.params.noise_var) <= 1.0


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_duplicates_and_near_singular_stay_finite(dtype):
    ctx = jax.enable_x64(dtype == np.float64)
    with ctx:
        xd = np.concatenate([X[:12], X[:12], X[:4]]).astype(dtype)
        td = np.concatenate([T[:12], T[:12] + 0.1, T[:4]]).astype(dtype)
        for lengthscale in (np.array([0.7, 1.3]), np.array([1e3, 1e3])):  # duplicates; a rank-1 kernel
            params = gp.make_params(D, 0.5625, lengthscale, 0.0, dtype=dtype)
            states = [condition(CONFIG, params, xd, td)]
            # float32 refactorisation is the ladder of condition, already in states[0]
            for config in (CONFIG, REFACTOR) if dtype == np.float64 else (CONFIG,):
                state = gp.init(config, params)
                for i in range(len(xd)):
                    state = add(config, state, xd[i], td[i])
                states.append(state)
            for state in states:
                mean, var = predict(state, XQ.astype(dtype))
                post = posterior(state, XQ[0].astype(dtype))
                leaves = [mean, var, gp.log_marginal_likelihood(state), *jax.tree_util.tree_leaves(post)]
                assert all(bool(jnp.all(jnp.isfinite(v))) for v in leaves)
                assert mean.dtype == dtype
            assert float(states[0].jitter) > 0.0  # the ladder escalated


def test_vmap_over_gps_equals_loop(x64):
    counts = np.array([30, 17, 25])
    xs = np.stack([X, X[::-1], X + 0.5])
    ts = np.stack([T, T[::-1], np.cos(X[:, 0])])
    params = [
        _params(signal_var=s, lengthscale=np.array([l, 1.0]), noise_var=v)
        for s, l, v in [(0.5, 0.7, 1e-2), (1.0, 0.4, 1e-3), (0.2, 1.5, 0.1)]
    ]
    batched_params = jax.tree_util.tree_map(lambda *a: jnp.stack(a), *params)
    cond_b = jax.jit(jax.vmap(gp.condition, (None, 0, 0, 0, 0)), static_argnums=0)
    states = cond_b(CONFIG, batched_params, xs, ts, counts)
    states = jax.jit(jax.vmap(gp.add, (None, 0, None, None)), static_argnums=0)(CONFIG, states, XQ[0], jnp.asarray(0.3))
    means, vars_ = jax.jit(jax.vmap(gp.predict, (0, None)))(states, XQ)
    lmls = jax.vmap(gp.log_marginal_likelihood)(states)
    for b in range(3):
        ref = add(CONFIG, condition(CONFIG, params[b], xs[b, : counts[b]], ts[b, : counts[b]]), XQ[0], 0.3)
        mean, var = predict(ref, XQ)
        np.testing.assert_allclose(means[b], mean, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(vars_[b], var, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(lmls[b], gp.log_marginal_likelihood(ref), rtol=1e-12)
        assert int(states.count[b]) == counts[b] + 1


def test_float32_close_to_float64():
    state = condition(CONFIG, gp.make_params(D, **HYPER, dtype=jnp.float32), X.astype(np.float32), T.astype(np.float32))
    mean, var = predict(state, XQ.astype(np.float32))
    assert mean.dtype == jnp.float32 and state.chol.dtype == jnp.float32
    with jax.enable_x64(True):
        ref = _sklearn(False).predict(XQ, return_std=True)
    np.testing.assert_allclose(mean, ref[0], atol=2e-4)
    np.testing.assert_allclose(np.sqrt(var), ref[1], atol=2e-3)


def test_bad_input():
    params = gp.make_params(D, **HYPER, dtype=jnp.float32)
    state = gp.init(CONFIG, params)
    with pytest.raises(ValueError, match="xq"):
        gp.predict(state, XQ[:, :1])
    with pytest.raises(ValueError, match="x has shape"):
        gp.posterior(state, XQ[0, :1])
    with pytest.raises(ValueError, match="x has shape"):
        gp.add(CONFIG, state, np.zeros(3), 0.0)
    with pytest.raises(ValueError, match="x has shape"):
        gp.condition(CONFIG, params, X[:, :1], T)
    with pytest.raises(ValueError, match="y has shape"):
        gp.condition(CONFIG, params, X, T[:5])
    with pytest.raises(ValueError, match="noise_var"):
        gp.make_params(D, noise_var=-1e-3)
    with pytest.raises(ValueError, match="lengthscale"):
        gp.make_params(D, lengthscale=np.array([1.0, -0.5]))
    with pytest.raises(ValueError, match="lengthscale"):
        gp.make_params(D, lengthscale=np.ones(3))
    with pytest.raises(ValueError, match="signal_var"):
        gp.make_params(D, signal_var=0.0)
    with pytest.raises(ValueError, match="noise_var"):
        gp.condition(CONFIG, params.replace(noise_var=jnp.asarray(-1.0)), X, T)
    with pytest.raises(ValueError, match="capacity"):
        gp.condition(CONFIG, params, np.zeros((CAP + 1, D)), np.zeros(CAP + 1))
    small = gp.Config(n_dims=D, capacity=5)
    with pytest.raises(ValueError, match="capacity"):
        gp.add(small, gp.init(small, params).replace(count=jnp.asarray(5, jnp.int32)), X[5], T[5])
    with pytest.raises(ValueError, match="count"):
        gp.condition(CONFIG, params, X[:5], T[:5], count=6)
    with pytest.raises(ValueError, match="update"):
        gp.Config(n_dims=D, capacity=5, update="downdate")
    with pytest.raises(ValueError, match="jitters"):
        gp.Config(n_dims=D, capacity=5, jitters=(1e-3, 0.0))
    with pytest.raises(ValueError, match="bounds"):
        gp.FitConfig(noise_var_bounds=(0.0, 1.0))
    with pytest.raises(ValueError, match="method"):
        gp.FitConfig(method="bfgs")
    with pytest.raises(ValueError, match="gtol"):
        gp.FitConfig(gtol=-1.0)
    with pytest.raises(ValueError, match="fit_"):
        gp.FitConfig(fit_signal_var=False, fit_lengthscale=False, fit_noise_var=False)
