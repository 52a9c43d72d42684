"""The online data-collection / FQI / evaluation cycle (mpjax.value.online)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mpjax.value import ce_fqi, fqi, lawer, online
from tasks import registry

CFG = online.Config(n_cycles=2, n_fixed=1, n_random=1, horizon=12)


@pytest.fixture(scope="module")
def tasks():
    return registry.make("pendulum-swingup"), registry.make("pendulum-swingup", start="random")


@pytest.fixture(scope="module")
def lawer_setup(tasks):
    config = lawer.Config(n_iterations=3)
    params = lawer.default_params(config, [30.0, 3.0], [2.0], tasks[0].action_low, tasks[0].action_high, ridge=1e-3)
    return online.lawer_method(config), params


def test_collect_uniform_transitions(tasks):
    data = jax.jit(online.collect_uniform, static_argnums=3)(jax.random.PRNGKey(0), *tasks, CFG)
    n = CFG.per_cycle
    assert isinstance(data, fqi.Transitions)
    assert data.s.shape == (n, 2) and data.a.shape == (n, 1) and data.r.shape == (n,) and data.s_next.shape == (n, 2)
    assert bool(jnp.all(data.valid)) and not bool(jnp.any(data.terminal))
    order = jnp.argsort(data.stamp)
    s, s_next = data.s[order], data.s_next[order]
    t = CFG.horizon
    np.testing.assert_allclose(s_next[: t - 1], s[1:t])  # successor of step t is the state of step t+1
    np.testing.assert_allclose(s[0], [-np.pi, 0.0], atol=1e-6)  # fixed start: the bottom (wrapped)
    assert bool(jnp.all(jnp.abs(data.a) <= 5.0))


def test_cycle_jit_vmap_and_no_recompile(tasks, lawer_setup):
    method, params = lawer_setup
    keys = jax.random.split(jax.random.PRNGKey(1), 2)
    out = online.run_trials(keys, *tasks, method, params, CFG, vmap=True)
    assert out["return"].shape == (2, 2)
    assert out["actions"].shape == (2, 2, CFG.horizon, 1) and out["observations"].shape == (2, 2, CFG.horizon, 2)
    np.testing.assert_array_equal(out["n_valid"], [[24, 48]] * 2)
    assert np.all(np.isfinite(out["return"])) and not np.any(out["nonfinite"])
    # one compiled cycle: a second call with other params and key does not recompile
    step = online._cycle_jit
    state = online.init(jax.random.PRNGKey(2), *tasks, CFG)
    state, _ = step(jax.random.PRNGKey(3), *tasks, method, CFG, params, state)
    size = step._cache_size()
    tau2 = params.replace(tau=jnp.asarray(2.0, params.tau.dtype))
    state, _ = step(jax.random.PRNGKey(4), *tasks, method, CFG, tau2, state)
    assert step._cache_size() == size  # τ is traced
    assert int(state.cycles) == 3 and int(fqi.n_valid(state.data)) == 48  # full capacity: oldest overwritten


def test_run_host_loop_and_growing_capacity(tasks, lawer_setup):
    method, params = lawer_setup
    out = online.run(jax.random.PRNGKey(0), *tasks, method, params, CFG)  # capacities 24, then 48
    np.testing.assert_array_equal(out["n_valid"], [24, 48])
    assert out["cycle_s"].shape == (2,) and np.all(np.isfinite(out["return"]))
    cfg = online.Config(n_cycles=5, n_fixed=1, n_random=1, horizon=12)
    assert [online._bucket(cfg, c) for c in (1, 2, 3, 4, 5)] == [24, 48, 96, 96, 120]


def test_host_method_ce_tree(tasks):
    config = ce_fqi.make_config("tree", 2, 1, 2, n_trees=3)
    params = ce_fqi.default_params(config, tasks[0].action_low, tasks[0].action_high)
    method = online.ce_method(config)
    assert method.host and method.name == "CE-Tree"
    out = online.run(jax.random.PRNGKey(0), *tasks, method, params, CFG)
    assert out["return"].shape == (2,) and out["actions"].shape == (2, CFG.horizon, 1)
    np.testing.assert_array_equal(out["n_valid"], [24, 48])
    assert np.all(np.abs(out["actions"]) <= 5.0)


@pytest.mark.parametrize(
    "build, match",
    [
        (lambda: online.Config(n_cycles=0, n_fixed=1, n_random=1, horizon=5), "n_cycles"),
        (lambda: online.Config(n_cycles=1, n_fixed=0, n_random=0, horizon=5), "n_fixed"),
        (lambda: online.Method(name="x", fit=len), "act"),
        (lambda: online.Method(name="x", fit=len, host=True), "act_batch"),
    ],
)
def test_bad_input_raises(build, match):
    with pytest.raises(ValueError, match=match):
        build()


def test_the_lawer_experiment_collects_the_thesis_episodes_per_cycle():
    from tasks.experiments import lawer as exp

    per_cycle = {k: exp.online_config(s, exp.FULL).per_cycle for k, s in exp.SETTINGS.items()}
    assert per_cycle == {"pendulum": 1500, "acrobot": 5000, "puddle-2d": 2000, "puddle-3d": 2000}
    for setting in exp.SETTINGS.values():  # the collected episodes are the task's own horizon
        assert setting.horizon == exp.task_pair(setting)[0].spec.horizon
