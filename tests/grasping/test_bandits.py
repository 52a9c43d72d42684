"""The continuum-armed bandit baselines of mpjax.grasping (ucbc, cab1, zooming) and their handle, bandits."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mpjax.grasping import bandits as bd
from mpjax.grasping import cab1, ucbc, zooming

PEAK = 0.7
# exploration constants in the range the cgb-bandit reproduction tunes them to
TUNED = {
    "ucbc": {"exploration": 0.1},
    "cab1": {"exploration": 0.1, "arm_scale": 2.0},
    "zooming": {"radius_constant": 0.1},
}


def _f(x):
    """A known unimodal reward on [0, 1], maximal (1) at x = 0.7."""
    return jnp.exp(-0.5 * ((x - PEAK) / 0.1) ** 2)


def _pull(key, action):
    f = _f(action[0])
    return jnp.clip(f + jax.random.uniform(key, (), minval=-0.05, maxval=0.05), 0.0, 1.0), f


def _run(name, n_trials, key, **overrides):
    b = bd.get(name)
    config = b.config_cls()
    params = b.default_params(config, **overrides)

    def go(k):
        return bd.simulate(
            k,
            lambda kk, s: b.ask(kk, config, params, s),
            lambda s, a, r: b.tell(config, params, s, a, r),
            b.init(config, params),
            _pull,
            n_trials,
        )

    return jax.jit(go), key


@pytest.fixture(scope="module")
def runs():
    out = {}
    for name in bd.BANDITS:
        go, _ = _run(name, 1000, None, **TUNED[name])
        out[name] = jax.tree_util.tree_map(np.asarray, go(jax.random.PRNGKey(0)))
    return out


@pytest.mark.parametrize("name", list(bd.BANDITS))
def test_baselines_concentrate_near_the_maximum(runs, name):
    state, trace = runs[name]
    x = trace["action"][:, 0]
    assert trace["action"].shape == (1000, 1) and np.all((x >= 0.0) & (x <= 1.0))
    late = x[-200:]
    assert np.mean(np.abs(late - PEAK) < 0.1) > 0.8, np.median(np.abs(late - PEAK))
    assert trace["expected"][-200:].mean() > 0.8  # UCBC: at most 0.86, the mean of f over [0.7, 0.8]
    assert trace["expected"][-200:].mean() > trace["expected"][:50].mean() + 0.1  # it learns
    assert int(state.t) == 1000 and int(state.nonfinite) == 0


def test_ucbc_plays_uniformly_in_its_interval_and_credits_it(runs):
    state, trace = runs["ucbc"]
    x, arm = trace["action"][:, 0], trace["arm"]
    np.testing.assert_array_equal(np.floor(x * 10).clip(0, 9).astype(int), arm)
    np.testing.assert_array_equal(np.bincount(arm, minlength=10), state.counts)
    assert set(arm[:10]) == set(range(10))  # every interval once first (index +∞)


def test_cab1_doubles_its_phases_with_a_denser_grid(runs):
    _, trace = runs["cab1"]
    config = cab1.Config()
    params = cab1.default_params(config, **TUNED["cab1"])
    phase = trace["phase"]
    starts = [int(np.argmax(phase == k)) for k in range(1, int(phase.max()) + 1)]
    np.testing.assert_array_equal(starts, 16 * (2 ** np.arange(1, len(starts) + 1) - 1))  # L_k = 16·2^k
    k = np.asarray([int(cab1.n_arms(config, params, p)[0]) for p in range(int(phase.max()) + 1)])
    length = 16.0 * 2.0 ** np.arange(len(k))
    np.testing.assert_array_equal(k, np.ceil(2.0 * (length / np.log(length)) ** (1 / 3)))
    np.testing.assert_array_equal(trace["n_arms"], k[phase])
    x, arm = trace["action"][:, 0], trace["arm"]
    np.testing.assert_allclose(x, (arm + 0.5) / trace["n_arms"], atol=1e-6)  # cell centres


def test_zooming_activation_is_exact_and_zooms_in(runs):
    _, trace = runs["zooming"]
    n_arms = trace["n_arms"]
    assert n_arms[0] == 1 and n_arms.max() >= 4  # arms are added where the confidence radii shrink
    config = zooming.Config(capacity=16)
    params = zooming.default_params(config, radius_constant=0.05)
    rng = np.random.default_rng(0)
    grid = np.linspace(0.0, 1.0, 20001)
    activate = jax.jit(lambda s: zooming._activate(config, params, s))
    for trial in range(6):
        n = int(rng.integers(1, 12))
        state = zooming.init(config, params)
        active = np.arange(16) < n
        state = state.replace(
            position=jnp.asarray(np.where(active, rng.uniform(size=16), 0.0), jnp.float32),
            counts=jnp.asarray(rng.integers(0, 40, size=16) * active, jnp.int32),
            active=jnp.asarray(active),
            phase=jnp.asarray(trial % 3, jnp.int32),
        )
        new = activate(state)
        pos, radius = np.asarray(state.position)[:n], np.asarray(zooming.radius(params, state))[:n]
        covered = (np.abs(grid[:, None] - pos[None, :]) <= radius[None, :]).any(axis=1)
        nearest = np.abs(grid[:, None] - pos[None, :]).min(axis=1)
        if covered.all():
            assert int(new.active.sum()) == n
            continue
        assert int(new.active.sum()) == n + 1
        x = float(new.position[n])
        assert np.all(np.abs(x - pos) >= radius - 1e-5)  # uncovered (up to the ball's edge)
        assert np.abs(x - pos).min() >= nearest[~covered].max() - 1e-3  # the farthest uncovered point


def test_scan_equals_python_loop_and_no_recompile():
    b = bd.get("zooming")
    config = b.config_cls(capacity=8)
    params = b.default_params(config, radius_constant=0.05)
    ask = jax.jit(lambda k, s: b.ask(k, config, params, s))
    tell = jax.jit(lambda s, a, r: b.tell(config, params, s, a, r))

    def run(key):
        return bd.simulate(key, ask, tell, b.init(config, params), _pull, 12)

    go = jax.jit(run)
    final, trace = go(jax.random.PRNGKey(5))
    state = b.init(config, params)
    for t, k in enumerate(jax.random.split(jax.random.PRNGKey(5), 12)):
        k_ask, k_pull = jax.random.split(k)
        action, _ = ask(k_ask, state)
        reward, _ = _pull(k_pull, action)
        np.testing.assert_allclose(action, trace["action"][t], rtol=1e-6)
        state = tell(state, action, reward)
    for a, c in zip(jax.tree_util.tree_leaves(state), jax.tree_util.tree_leaves(final), strict=True):
        np.testing.assert_allclose(a, c, rtol=1e-6)
    go(jax.random.PRNGKey(6))
    assert go._cache_size() == 1


def test_nonfinite_reward_is_worst_and_counted():
    config = ucbc.Config(n_intervals=4)
    params = ucbc.default_params(config)
    state = ucbc.tell(config, params, ucbc.init(config, params), jnp.array([0.3]), jnp.array(jnp.nan))
    assert int(state.nonfinite) == 1 and int(state.counts[1]) == 1 and float(state.sums[1]) == 0.0


def test_bad_input_is_a_value_error():
    with pytest.raises(ValueError, match="bandit 'ucb' is not known; allowed: ucbc, cab1, zooming"):
        bd.get("ucb")
    with pytest.raises(ValueError, match=r"ucbc.Config.n_intervals=0 must be an integer >= 1"):
        ucbc.Config(n_intervals=0)
    with pytest.raises(ValueError, match=r"zooming.Config.capacity=1.5"):
        zooming.Config(capacity=1.5)
    with pytest.raises(ValueError, match=r"ucbc.Params.exploration=-1.0 must be > 0"):
        ucbc.default_params(ucbc.Config(), exploration=-1.0)
    with pytest.raises(ValueError, match=r"low=1.0 must be < high=0.0"):
        cab1.default_params(cab1.Config(), low=1.0, high=0.0)
    with pytest.raises(ValueError, match=r"first_phase=1 must be >= 2"):
        zooming.default_params(zooming.Config(), first_phase=1)
    config = ucbc.Config()
    params = ucbc.default_params(config)
    state = ucbc.init(config, params)
    with pytest.raises(ValueError, match=r"action must have shape \(1,\); got \(2,\)"):
        ucbc.tell(config, params, state, jnp.zeros(2), jnp.zeros(()))
    with pytest.raises(ValueError, match=r"reward must be a scalar \(\); got shape \(1,\)"):
        ucbc.tell(config, params, state, jnp.zeros(1), jnp.zeros(1))
    with pytest.raises(ValueError, match="n_trials=0"):
        bd.simulate(jax.random.PRNGKey(0), None, None, state, None, 0)
