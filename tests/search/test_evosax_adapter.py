"""evosax strategies through mpjax's search protocol (:mod:`mpjax.search.evosax_adapter`).

The reference is evosax itself: the adapter, driven by :func:`mpjax.search.base.run`, must
produce the strategy's own ask/tell iterates when fed the same keys (the base's key schedule
replayed by hand), for CMA-ES and SNES.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

pytest.importorskip("evosax", reason="evosax is not installed (pip install 'evosax>=0.3.2', or the test extra)")

from mpjax.search import base
from mpjax.search import evosax_adapter as ea

N, POP, GENS = 4, 8, 12


def sphere(x):
    return jnp.sum((x - 1.0) ** 2, axis=-1)


def _native(config: ea.Config, sigma0: float, key: jax.Array, mean: jax.Array) -> jax.Array:
    """evosax's own loop, keyed as base.run and the adapter key it: the mean after GENS."""
    es = ea.strategy(config)
    with jax.numpy_rank_promotion("allow"):  # evosax broadcasts implicitly
        params = es.default_params.replace(std_init=jnp.asarray(sigma0, jnp.float32))
        init_key, loop_key = jax.random.split(key)
        start_key, _ = jax.random.split(init_key)
        state = es.init(start_key, mean, params)
        for k in jax.random.split(loop_key, GENS):
            ask_key, _ = jax.random.split(k)
            ask_key, tell_key = jax.random.split(ask_key)
            population, state = es.ask(ask_key, state, params)
            state, _ = es.tell(tell_key, population, sphere(population), state, params)
    return state.mean


@pytest.mark.parametrize("strategy", ["CMA_ES", "SNES"])
def test_adapter_reproduces_evosax_own_loop(strategy):
    config = ea.Config(n=N, popsize=POP, strategy=strategy)
    params = ea.default_params(config, sigma0=0.5)
    key, mean = jax.random.PRNGKey(3), jnp.zeros(N, jnp.float32)
    result = jax.jit(lambda k: base.run(k, ea.METHOD, lambda _, x: sphere(x), mean, config, params, GENS))(key)
    np.testing.assert_allclose(ea.center(result.state), _native(config, 0.5, key, mean), rtol=1e-5, atol=1e-6)
    assert int(result.state.generation) == GENS
    assert result.metrics["best_f"].shape == (GENS,) and np.all(np.diff(result.metrics["best_f"]) <= 0)


def test_cma_es_converges_over_vmapped_runs_and_ranks_nan_worst():
    config = ea.Config(n=N, popsize=POP, strategy="CMA_ES")
    params = ea.default_params(config, sigma0=0.5)

    def objective(x):  # a NaN region: the base sanitises it before evosax sees it
        return jnp.where(x[0] > 3.0, jnp.nan, sphere(x))

    run = jax.jit(jax.vmap(lambda k: base.minimize(k, ea.METHOD, objective, jnp.zeros(N), config, params, 80)))
    result = run(jax.random.split(jax.random.PRNGKey(0), 3))
    assert np.all(np.isfinite(result.best_f)) and np.all(result.best_f < 1e-6)
    np.testing.assert_allclose(result.state.mean, np.ones((3, N)), atol=1e-2)


def test_strategy_options_reach_the_constructor():
    """Open_ES takes its scale from a constructor argument (no std_init): through Config.options."""
    import optax

    options = (("std_schedule", optax.constant_schedule(0.3)), ("optimizer", optax.sgd(0.05)))
    config = ea.Config(n=N, popsize=POP, strategy="Open_ES", options=options)
    assert float(ea.strategy(config).std_schedule(0)) == pytest.approx(0.3)
    result = jax.jit(lambda k: base.minimize(k, ea.METHOD, sphere, jnp.zeros(N), config, n_generations=30))(
        jax.random.PRNGKey(0)
    )
    assert float(result.best_f) < float(sphere(jnp.zeros(N)))  # it searched: below the start's cost 4
    with pytest.raises(ValueError, match="has no std_init; pass its initial scale"):
        ea.METHOD.init(jax.random.PRNGKey(0), jnp.zeros(N), config, ea.default_params(config, sigma0=0.5))


def test_bad_config_names_the_argument():
    with pytest.raises(ValueError, match=r"strategy='NoSuchES' is not known; allowed: .*CMA_ES"):
        ea.Config(n=3, popsize=4, strategy="NoSuchES")
    with pytest.raises(ValueError, match="popsize"):
        ea.Config(n=3, popsize=1)
    with pytest.raises(ValueError, match="options=.*must be a tuple of"):
        ea.Config(n=3, popsize=4, options={"std_schedule": 0.3})
    with pytest.raises(ValueError, match="sigma0"):
        config = ea.Config(n=3, popsize=4)
        ea.METHOD.init(jax.random.PRNGKey(0), jnp.zeros(3), config, ea.default_params(config, sigma0=-1.0))
