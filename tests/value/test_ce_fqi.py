"""CE max and the CE-FQI Q regressors (CE-Tree / CE-LWR / CE-Net) of thesis §4.5."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mpjax.value import ce_fqi, fqi


def _concave_q(s, a):
    # Q(s, a) = −|a − c(s)|², maximum 0 at a = c(s) = 0.5 s[:, :da] (inside the box [−2, 2])
    return -jnp.sum((a - 0.5 * s[:, : a.shape[1]]) ** 2, axis=1)


@pytest.mark.parametrize("da", [1, 2, 3])
def test_ce_max_finds_the_max_of_a_concave_q(da):
    config = ce_fqi.CEConfig(da)
    assert config.samples == {1: 10, 2: 25, 3: 64}[da]  # thesis §4.5
    assert config.elites == {1: 3, 2: 8, 3: 19}[da]
    s = jax.random.uniform(jax.random.PRNGKey(0), (64, 3), minval=-1.0, maxval=1.0)
    low, high = -2.0 * jnp.ones(da), 2.0 * jnp.ones(da)
    a, q = jax.jit(lambda k, s: ce_fqi.ce_max(k, _concave_q, s, low, high, config))(jax.random.PRNGKey(1), s)
    assert a.shape == (64, da) and q.shape == (64,)
    np.testing.assert_allclose(q, _concave_q(s, a), rtol=1e-5, atol=1e-6)
    # CE reaches near the optimum: far better than the expected best of the uniform first set
    uniform_best = jnp.max(
        _concave_q(
            s[:, None].repeat(config.samples, 1).reshape(-1, 3),
            jax.random.uniform(jax.random.PRNGKey(2), (64 * config.samples, da), minval=-2.0, maxval=2.0),
        ).reshape(64, -1),
        axis=1,
    )
    assert float(jnp.median(q)) > 0.5 * float(jnp.median(uniform_best))
    assert float(jnp.median(q)) > -0.02 * da and float(jnp.quantile(q, 0.1)) > -0.15 * da  # CE may stall on a few
    # the host (numpy) version agrees in quality
    qh = lambda s, a: np.asarray(_concave_q(jnp.asarray(s), jnp.asarray(a)))  # noqa: E731
    _, q_host = ce_fqi.ce_max_host(
        np.random.default_rng(0), qh, np.asarray(s), np.asarray(low), np.asarray(high), config
    )
    assert float(np.median(q_host)) > -0.02 * da and float(np.quantile(q_host, 0.1)) > -0.15 * da


def test_ce_max_treats_nan_as_worst():
    config = ce_fqi.CEConfig(1)
    q_fn = lambda s, a: jnp.where(a[:, 0] > 0, jnp.nan, -((a[:, 0] + 1.0) ** 2))  # noqa: E731
    a, q = ce_fqi.ce_max(jax.random.PRNGKey(0), q_fn, jnp.zeros((8, 1)), -jnp.ones(1) * 2, jnp.ones(1) * 2, config)
    assert bool(jnp.all(jnp.isfinite(q))) and bool(jnp.all(a <= 0))


@pytest.fixture(scope="module")
def smooth_data():
    key = jax.random.PRNGKey(3)
    x = jax.random.uniform(key, (500, 3), minval=-1.0, maxval=1.0)
    f = lambda x: jnp.sin(2.0 * x[:, 0]) + x[:, 1] * x[:, 2]  # noqa: E731
    xt = jax.random.uniform(jax.random.PRNGKey(4), (200, 3), minval=-0.8, maxval=0.8)
    return x, f(x), xt, f(xt)


@pytest.mark.parametrize("regressor", ce_fqi.REGRESSORS)
def test_regressor_fits_a_smooth_function(regressor, smooth_data):
    x, y, xt, yt = smooth_data
    config = ce_fqi.QConfig(regressor, 2, 1, epochs=300 if regressor == "net" else 600)
    params = ce_fqi.default_q_params(config, state_metric=jnp.full(2, 4.0), action_metric=jnp.full(1, 4.0))
    valid = jnp.arange(500) < 450  # the last rows are "empty" and hold garbage
    y_bad = jnp.where(valid, y, 1e3)
    model = ce_fqi.fit_q(jax.random.PRNGKey(0), config, params, x, y_bad, valid)
    pred = np.asarray(ce_fqi.q_value(config, params, model, xt[:, :2], xt[:, 2:]))
    rmse = float(np.sqrt(np.mean((pred - np.asarray(yt)) ** 2)))
    assert rmse < 0.2 * float(jnp.std(yt)), rmse


def test_ce_fqi_lwr_runs_jitted_and_improves_on_a_bandit():
    # one-step problem with terminal transitions: Q*(s, a) = r(s, a) = −(a − s)², V*(s') irrelevant
    key = jax.random.PRNGKey(5)
    s = jax.random.uniform(key, (300, 1), minval=-1.0, maxval=1.0)
    a = jax.random.uniform(jax.random.PRNGKey(6), (300, 1), minval=-2.0, maxval=2.0)
    tr = fqi.make_transitions(s, a, -((a - s) ** 2)[:, 0], s, terminal=jnp.ones(300, bool))
    config = ce_fqi.make_config("lwr", 1, 1, 3)
    params = ce_fqi.default_params(config, [-2.0], [2.0], state_metric=[4.0], action_metric=[2.0])
    model = jax.jit(lambda k, t: ce_fqi.fit(k, config, params, t).model)(jax.random.PRNGKey(0), tr)
    act = jax.jit(lambda m, s, k: ce_fqi.act(k, config, params, m, s, jnp.zeros((), bool)))
    for s0 in (-0.5, 0.0, 0.5):
        assert abs(float(act(model, jnp.array([s0]), jax.random.PRNGKey(1))[0]) - s0) < 0.3


def test_ce_fqi_tree_host_run():
    s = jax.random.uniform(jax.random.PRNGKey(7), (200, 1), minval=-1.0, maxval=1.0)
    a = jax.random.uniform(jax.random.PRNGKey(8), (200, 1), minval=-2.0, maxval=2.0)
    tr = fqi.make_transitions(s, a, -((a - s) ** 2)[:, 0], s)
    config = ce_fqi.make_config("tree", 1, 1, 3)
    params = ce_fqi.default_params(config, [-2.0], [2.0])
    result = ce_fqi.fit(jax.random.PRNGKey(0), config, params, tr)
    assert result.v_next.shape == (200,) and result.metrics["delta_v"].shape == (3,)
    acts = ce_fqi.act_host(config, params, result.model, np.zeros((4, 1)), np.random.default_rng(0), True)
    assert acts.shape == (4, 1) and np.all(np.abs(acts) <= 2.0)


@pytest.mark.parametrize(
    "build, match",
    [
        (lambda: ce_fqi.CEConfig(0), "action_dim"),
        (lambda: ce_fqi.CEConfig(1, elite_fraction=1.5), "elite_fraction"),
        (lambda: ce_fqi.QConfig("svm", 2, 1), "regressor"),
        (lambda: ce_fqi.make_config("net", 2, 1, 0), "n_iterations"),
        (lambda: ce_fqi.default_params(ce_fqi.make_config("net", 2, 1, 1), [1.0], [-1.0]), "action_low"),
        (lambda: ce_fqi.default_params(ce_fqi.make_config("net", 2, 1, 1), [-1.0], [1.0], gamma=1.5), "gamma"),
    ],
)
def test_bad_input_raises(build, match):
    with pytest.raises(ValueError, match=match):
        build()
