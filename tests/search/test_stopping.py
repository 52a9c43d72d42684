"""The search base's stopping rules and its protocol (registry-driven parameters, typed evaluation).

Small problems (n = 2..4, sphere / a constant): a handful of compilations in all.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mpjax.search import METHODS, base, cmaes, stopping

FAST_COMPILE = {"xla_backend_optimization_level": 0}
jit = functools.partial(jax.jit, compiler_options=FAST_COMPILE, static_argnames=("rules", "name", "maximize"))


def sphere(x):
    return jnp.sum(x**2)


@jit
def _minimize(key, rules, name="cmaes", maximize=False):
    method = METHODS.get(name)
    config = method.config(n=3)
    objective = (lambda x: -sphere(x)) if maximize else sphere
    return base.minimize(key, method, objective, jnp.full(3, 2.0), config, None, 60, maximize=maximize, stopping=rules)


def _first_stop(result):
    stopped = np.asarray(result.metrics["stopped"])
    return int(np.argmax(stopped)) if stopped.any() else None


def test_target_f_stops_and_freezes_the_search():
    result = _minimize(jax.random.key(0), stopping.Stopping(target_f=1e-3))
    g = _first_stop(result)
    assert g is not None and 0 < g < 59
    best = np.asarray(result.metrics["best_f"])
    assert best[g] <= 1e-3 < best[g - 1]  # it stops at the first generation that reaches it
    reasons = np.asarray(result.metrics["stop_reason"])
    assert set(reasons[:g]) == {0} and set(reasons[g:]) == {stopping.REASONS.index("target_f")}
    evals = np.asarray(result.metrics["evaluations"])
    assert np.all(evals[g:] == evals[g])  # nothing is evaluated after the stop
    assert float(result.best_f) == pytest.approx(float(best[g]))
    assert int(result.state.generation) == g + 1


def test_target_f_in_the_objective_sign_when_maximizing():
    result = _minimize(jax.random.key(0), stopping.Stopping(target_f=-1e-3), maximize=True)
    g = _first_stop(result)
    assert g is not None and np.asarray(result.metrics["best_f"])[g] >= -1e-3


def test_each_rule_fires_with_its_reason():
    key = jax.random.key(1)
    lam = cmaes.Config(n=3).popsize
    by_evals = _minimize(key, stopping.Stopping(max_evaluations=5 * lam))
    assert _first_stop(by_evals) == 4 and int(by_evals.metrics["stop_reason"][-1]) == 1
    tolx = _minimize(key, stopping.Stopping(tolx=1e-2))
    g = _first_stop(tolx)
    assert g is not None and int(tolx.metrics["stop_reason"][g]) == stopping.REASONS.index("tolx")
    assert float(jnp.max(cmaes.spread(tolx.state))) < 1e-2
    tolfun = _minimize(key, stopping.Stopping(tolfun=1e-6, tolfun_window=3))
    g = _first_stop(tolfun)
    assert g is not None and g >= 2 and int(tolfun.metrics["stop_reason"][g]) == stopping.REASONS.index("tolfun")


def test_stagnation_and_condition():
    flat = jax.jit(
        lambda key: base.minimize(
            key,
            "cem",
            lambda x: jnp.zeros(()),
            jnp.zeros(2),
            METHODS.get("cem").config(n=2),
            None,
            20,
            stopping=stopping.Stopping(tolstagnation=4),
        )
    )(jax.random.key(0))
    # a constant objective improves once (from +inf) and then never: stop after 4 more
    assert _first_stop(flat) == 4 and int(flat.metrics["stop_reason"][4]) == stopping.REASONS.index("tolstagnation")

    def ridge(x):  # an ill-conditioned quadratic: C's condition number grows
        return x[0] ** 2 + 1e8 * x[1] ** 2

    cond = jax.jit(
        lambda key: base.minimize(
            key,
            "cmaes",
            ridge,
            jnp.ones(2),
            cmaes.Config(n=2),
            None,
            200,
            stopping=stopping.Stopping(max_condition=1e4),
        )
    )(jax.random.key(0))
    g = _first_stop(cond)
    assert g is not None and int(cond.metrics["stop_reason"][g]) == stopping.REASONS.index("max_condition")
    assert float(np.asarray(cond.metrics["condition"])[g]) > 1e4


def test_no_stopping_leaves_the_search_as_it_was():
    key = jax.random.key(2)
    config = cmaes.Config(n=3)
    plain = jax.jit(lambda k: base.minimize(k, "cmaes", sphere, jnp.full(3, 2.0), config, None, 10))(key)
    assert "stopped" not in plain.metrics
    never = jax.jit(
        lambda k: base.minimize(
            k, "cmaes", sphere, jnp.full(3, 2.0), config, None, 10, stopping=stopping.Stopping(target_f=-1.0)
        )
    )(key)
    # two programs (with and without the rules' bookkeeping): equal up to float32 rounding (bit
    # for bit with XLA's default flags; with the suite's -O0 and loop emitters, tests/conftest.py,
    # 10 generations moved one coordinate by 3.3e-5 relative)
    np.testing.assert_allclose(plain.best_x, never.best_x, rtol=1e-4, atol=1e-7)
    np.testing.assert_allclose(plain.metrics["best_f"], never.metrics["best_f"], rtol=1e-5, atol=1e-9)


def test_run_to_target_counts_the_evaluations_and_vmaps():
    config = cmaes.Config(n=2)
    run = jax.jit(
        jax.vmap(lambda k: base.run_to_target(k, "cmaes", sphere, jnp.full(2, 3.0), config, 1e-6, max_generations=300))
    )
    out = run(jax.random.split(jax.random.key(3), 4))
    assert bool(jnp.all(out.reached)) and bool(jnp.all(out.best_f <= 1e-6))
    np.testing.assert_array_equal(out.evaluations, out.generations * config.popsize)
    capped = jax.jit(
        lambda k: base.run_to_target(k, "cmaes", sphere, jnp.full(2, 3.0), config, -1.0, max_generations=7)
    )(jax.random.key(0))
    assert not bool(capped.reached) and int(capped.generations) == 7 and int(capped.evaluations) == 7 * config.popsize


def test_bad_stopping_input():
    with pytest.raises(ValueError, match="Stopping.tolx=-1"):
        stopping.Stopping(tolx=-1.0)
    with pytest.raises(ValueError, match="Stopping.max_evaluations=0"):
        stopping.Stopping(max_evaluations=0)
    with pytest.raises(ValueError, match="tolx needs a method with a search scale; 'finite_difference'"):
        method = METHODS.get("finite_difference")
        base.start(
            jax.random.key(0),
            method,
            jnp.zeros(2),
            method.config(n=2),
            method.default_params(method.config(n=2)),
            stopping.Stopping(tolx=1e-3),
        )
    with pytest.raises(ValueError, match="needs a fitness method"):
        base.run_to_target(jax.random.key(0), "pi2", sphere, jnp.zeros(2), METHODS.get("pi2").config(n=2), 0.0)


def test_every_method_builds_from_the_registry_alone():
    for name in METHODS.names():
        method = METHODS.get(name)
        assert isinstance(method.evaluation, base.Evaluation)
        config = method.config(n=3)
        params = method.default_params(config)
        state = method.init(jax.random.key(0), jnp.zeros(3), config, params)
        assert state.generation.dtype == jnp.int32 and state.mean.shape == (3,)
        with pytest.raises(ValueError, match="has no field"):
            method.default_params(config, not_a_field=1.0)
    # overrides keep each field's dtype
    params = cmaes.default_params(cmaes.Config(n=3), sigma0=0.3)
    assert params.sigma0.dtype == jnp.float32 and float(params.sigma0) == pytest.approx(0.3)
    with pytest.raises(ValueError, match="mean has shape"):
        METHODS.get("cem").init(jax.random.key(0), jnp.zeros(4), METHODS.get("cem").config(n=3), None)


def test_flat_fitness_raises_sigma_and_stops_with_its_reason():
    """A constant objective (issue 26): CMA-ES raises σ on every flat generation (cmaes.m, pycma)
    instead of letting it random-walk, counts it, and tolflatfitness stops with its reason."""
    run = jax.jit(
        lambda key, rules: base.minimize(
            key, "cmaes", lambda x: jnp.zeros(()), jnp.zeros(3), cmaes.Config(n=3), None, 12, stopping=rules
        ),
        static_argnums=1,
    )
    free = run(jax.random.key(0), stopping.Stopping(max_evaluations=10**6))
    assert np.all(np.asarray(free.metrics["flat_fitness"]) == 1)
    sigma = np.asarray(free.metrics["sigma"])
    assert np.all(np.diff(np.log(sigma)) > 0.2) and np.all(np.isfinite(sigma))  # grows, never vanishes
    stopped = run(jax.random.key(0), stopping.Stopping(tolflatfitness=3))
    g = _first_stop(stopped)
    assert g == 2 and stopping.REASONS[int(stopped.metrics["stop_reason"][g])] == "tolflatfitness"
    with pytest.raises(ValueError, match="tolflatfitness"):
        stopping.Stopping(tolflatfitness=0)
