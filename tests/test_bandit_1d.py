"""Task ``bandit-1d``: the spline reward family of Kroemer et al. (2010) Sec. 4.1."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.interpolate import BSpline

from tasks import bandit_1d as b
from tasks import registry
from tests.conftest import float64

CFG = b.default_config()
GRID = np.linspace(0.0, 1.0, 513)


def _one(fns, i):
    return jax.tree_util.tree_map(lambda a: a[i], fns)


@pytest.fixture(scope="module")
def fns():
    return b.sample_functions(jax.random.PRNGKey(3), 6, CFG)


def test_functions_lie_in_unit_interval_with_min_0_and_max_1(fns):
    f = np.asarray(jax.jit(jax.vmap(lambda fn: b.reward(CFG, fn, jnp.asarray(GRID, jnp.float32))))(fns))
    assert f.shape == (6, GRID.size)
    assert f.min() >= 0.0 and f.max() <= 1.0
    np.testing.assert_allclose(f.max(axis=1), 1.0, atol=2e-3)  # normalised on a 4097-point grid
    np.testing.assert_allclose(f.min(axis=1), 0.0, atol=2e-3)
    assert np.abs(np.diff(f, axis=1)).max() < 0.2  # continuous: no jumps between neighbouring grid points
    x_star, f_star = b.optimum(CFG, _one(fns, 0))
    assert 0.0 <= float(x_star) <= 1.0 and float(f_star) == pytest.approx(1.0, abs=1e-6)


def test_functions_are_reproducible_from_the_key(fns):
    again = b.sample_functions(jax.random.PRNGKey(3), 6, CFG)
    prefix = b.sample_functions(jax.random.PRNGKey(3), 6, CFG)
    other = b.sample_functions(jax.random.PRNGKey(4), 6, CFG)
    for leaf, same, pre, diff in zip(*map(jax.tree_util.tree_leaves, (fns, again, prefix, other)), strict=True):
        np.testing.assert_array_equal(leaf, same)
        np.testing.assert_array_equal(leaf, pre)
        assert not np.allclose(leaf, diff)
    # function i depends only on split(key, n)[i]
    single = b.sample_function(jax.random.split(jax.random.PRNGKey(3), 6)[2], CFG)
    np.testing.assert_array_equal(single.coef, fns.coef[2])
    # the registered task's default member is function function_index of the benchmark set
    task = registry.make("bandit-1d", function_index=2, n_functions=6, seed=3)
    np.testing.assert_allclose(task.params.function.coef, fns.coef[2])


def test_basis_matches_scipy_bspline():
    with float64():
        fn = b.sample_function(jax.random.PRNGKey(0), CFG, jnp.float64)
        basis = np.asarray(jax.jit(lambda x: b.basis(CFG, x))(jnp.asarray(GRID)))
        ref = BSpline(CFG.knots(), np.asarray(fn.coef), CFG.degree)(GRID)
        np.testing.assert_allclose(basis @ np.asarray(fn.coef), ref, atol=1e-12)
        np.testing.assert_allclose(basis.sum(-1), 1.0, atol=1e-12)


def test_observations_and_expected_reward(fns):
    fn = _one(fns, 1)
    x = jnp.linspace(0.0, 1.0, 7)
    obs = jax.jit(lambda k, fn, x: b.observe(k, CFG, fn, x))(jax.random.PRNGKey(0), fn, jnp.broadcast_to(x, (4000, 7)))
    assert obs.shape == (4000, 7) and float(obs.min()) >= 0.0 and float(obs.max()) <= 1.0
    f = b.reward(CFG, fn, x)
    assert float(jnp.abs(obs - f[None, :]).max()) <= 0.05 + 1e-6  # noise of width 0.1
    np.testing.assert_allclose(obs.mean(0), b.expected_reward(CFG, fn, x), atol=2e-3)  # Eq. B1
    np.testing.assert_allclose(b.clipped_mean(jnp.array([0.0, 0.5, 1.0])), [0.0125, 0.5, 0.9875], atol=1e-7)
    assert b.max_expected_reward() == pytest.approx(0.9875)
    np.testing.assert_allclose(b.expected_reward(CFG, fn, x, noise_width=0.0), f)


def test_registered_task_is_one_pull():
    task = registry.make("bandit-1d")
    assert task.spec.horizon == 1 and task.spec.action_dim == 1 and task.spec.state_dim == 0
    state = task.reset(jax.random.PRNGKey(0))
    _, r, done = task.step(jax.random.PRNGKey(1), state, jnp.array([0.3]))
    assert bool(done) and 0.0 <= float(r) <= 1.0
    assert abs(float(r) - float(task.expected_reward(jnp.array([0.3])))) <= 0.05 + 1e-6


def test_bad_input_is_a_value_error(fns):
    fn = _one(fns, 0)
    with pytest.raises(ValueError, match="n=0 must be an integer >= 1"):
        b.sample_functions(jax.random.PRNGKey(0), 0)
    with pytest.raises(ValueError, match="degree=0"):
        b.default_config(degree=0)
    with pytest.raises(ValueError, match="n_coefficients=5 must be an integer >= 8"):
        b.default_config(n_coefficients=5)
    with pytest.raises(ValueError, match="noise_width=-0.1"):
        b.observe(jax.random.PRNGKey(0), CFG, fn, jnp.array(0.5), noise_width=-0.1)
    with pytest.raises(ValueError, match="x must be floating point"):
        b.reward(CFG, fn, jnp.array(1))
    with pytest.raises(ValueError, match=r"fn.coef must have shape \(\.\.\., 12\)"):
        b.reward(CFG, b.RewardFunction(coef=jnp.zeros(5), offset=jnp.zeros(()), scale=jnp.ones(())), 0.5)
    with pytest.raises(ValueError, match="function_index=100 must be < n_functions=100"):
        registry.make("bandit-1d", function_index=100)
    with pytest.raises(ValueError, match="horizon=2"):
        registry.make("bandit-1d", horizon=2)
    with pytest.raises(ValueError, match=r"within \[0, 1\]"):
        registry.make("bandit-1d", action_high=[2.0])
