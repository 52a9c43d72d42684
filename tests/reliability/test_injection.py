"""NaN and overflow injection (issue 26, item 3): the learners keep finite parameters, count the
bad samples in their metrics, and still improve on the clean part.

Each learner runs a few iterations of one compiled program in which a random 5–20 % of its
samples are made bad: NaN/±inf costs, NaN/inf sample rows (under ``jit``, where ``tell``
cannot refuse them), costs near float32's end (1e36 · sphere), NaN/inf dynamics, inf regression
targets, queries far from all data. The search methods share :meth:`mpjax.search.base.Method.tell`'s
hygiene; the other learners (PMP, LAWER/FQI, CGB, VIP) their own.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mpjax.search import METHODS, base

pytestmark = pytest.mark.reliability

# the programs here are small and run for milliseconds: XLA's backend optimisation costs more than it saves
FAST = {"xla_backend_optimization_level": 0}
jit = functools.partial(jax.jit, compiler_options=FAST)

N, GENERATIONS = 4, 40
X0 = jnp.full((N,), 2.0)


def _all_finite(tree) -> bool:
    return all(bool(jnp.all(jnp.isfinite(x))) for x in jax.tree.leaves(tree) if jnp.issubdtype(x.dtype, jnp.inexact))


def _record(record_property, case: str, injected, counted, samples) -> None:
    """What a test injected and what the learner counted, for ``scripts/injection.py``'s report
    (pytest's ``record_property``: the report's ``user_properties``; None where the test draws
    the bad samples inside the learner's program and only the learner's count is seen)."""
    as_int = lambda v: None if v is None else int(np.asarray(v))  # noqa: E731
    record_property(
        "injection",
        {"case": case, "injected": as_int(injected), "counted": as_int(counted), "samples": as_int(samples)},
    )


def sphere(x):
    return jnp.sum(x**2, axis=-1)


# fitness methods whose update is invariant to the scale of the costs (ranks or normalised
# differences): at 1e36 · sphere they must learn as at 1 · sphere; the others (finite
# differences: a gradient step proportional to the costs) must stay finite
SCALE_FREE = ("cmaes", "cem", "rwr", "pgpe")
FITNESS = [n for n in METHODS.names() if METHODS.get(n).evaluation == "fitness"]
SETTINGS = {"finite_difference": dict(learning_rate=0.05)}


@functools.cache
def search_program(name: str):
    """``(key, scale) -> (state, metrics (G,), injected (G, 2))``: G generations of ask →
    inject → tell; each generation a rate r ~ U[5 %, 20 %] of the sample rows become NaN/inf
    and (independently) r of the costs NaN, +inf or −inf; costs are ``scale`` · sphere."""
    method = METHODS.get(name)
    config = method.config(n=N, popsize=12)
    params = method.default_params(config, **SETTINGS.get(name, {}))

    def run(key, scale):
        def generation(state, key):
            k_ask, k_rate, k_rows, k_costs, k_kind = jax.random.split(key, 5)
            samples, state = method.ask(k_ask, state, config, params)
            lam = samples.shape[0]
            rate = jax.random.uniform(k_rate, (), minval=0.05, maxval=0.2)
            bad_rows = jax.random.uniform(k_rows, (lam,)) < rate
            bad_costs = (jax.random.uniform(k_costs, (lam,)) < rate) & ~bad_rows
            poison = jnp.array([jnp.nan, jnp.inf, -jnp.inf])[jax.random.randint(k_kind, (lam,), 0, 3)]
            costs = scale * sphere(samples)
            samples = jnp.where(bad_rows[:, None], poison[:, None], samples)
            costs = jnp.where(bad_costs, poison, costs)
            state, metrics = method.tell(state, samples, costs, config, params)
            return state, (metrics, jnp.stack([bad_costs.sum(), bad_rows.sum()]))

        state = method.init(jax.random.PRNGKey(0), X0, config, params)
        state, (metrics, injected) = jax.lax.scan(generation, state, jax.random.split(key, GENERATIONS))
        return state, metrics, injected

    return method, jit(run)


@pytest.mark.parametrize("name", FITNESS)
def test_search_methods_keep_finite_parameters_and_count_injected_samples(name, record_property):
    method, run = search_program(name)
    for scale in (1.0, 1e36):
        state, metrics, injected = run(jax.random.PRNGKey(3), jnp.float32(scale))
        assert _all_finite(state), (name, scale)
        _record(
            record_property,
            f"{name}, cost scale {scale:g}",
            np.asarray(injected).sum(),
            np.asarray(metrics["nonfinite"]).sum() + np.asarray(metrics["nonfinite_samples"]).sum(),
            None,
        )
        if scale > 1.0 and name not in SCALE_FREE:
            # a gradient step proportional to 1e36-sized cost differences: the method's maths,
            # which tell only keeps finite (its samples then overflow the objective itself)
            continue
        injected = np.asarray(injected)
        assert injected.sum() > 0
        np.testing.assert_array_equal(np.asarray(metrics["nonfinite"]), injected[:, 0])
        np.testing.assert_array_equal(np.asarray(metrics["nonfinite_samples"]), injected[:, 1])
        assert int(np.asarray(metrics["rejected"]).sum()) == 0, (name, scale)
        improved = float(sphere(method.center(state)) / sphere(X0))
        assert improved < 0.1, (name, scale, improved)


def _one_tell(name: str, costs_of, samples_of=lambda x, mean: x, n: int = N):
    method = METHODS.get(name)
    config = method.config(n=n, popsize=12)
    params = method.default_params(config)
    state = method.init(jax.random.PRNGKey(0), jnp.full((n,), 2.0), config, params)
    samples, state = method.ask(jax.random.PRNGKey(1), state, config, params)
    samples = samples_of(samples, method.center(state))
    return jax.jit(lambda s, x, f: method.tell(s, x, f, config, params))(state, samples, costs_of(samples))


@pytest.mark.parametrize("name", ["rwr", "pgpe"])
def test_costs_near_the_float_range_end_give_the_update_of_any_scale(name):
    """Found here: RWR's exp(−β (c − min)/span) and PGPE's normalised differences overflowed to
    NaN for costs ~1e38 (β·(c − min), c₊ + c₋, the costs' mean); they now work in units of an
    exact power of two, so the update is that of the same costs at a small scale."""
    ramp = jnp.linspace(-3e38, 3e38, 12, dtype=jnp.float32)
    huge, _ = _one_tell(name, lambda x: ramp + 0 * x[:, 0])
    small, _ = _one_tell(name, lambda x: ramp * 2.0**-100 + 0 * x[:, 0])
    assert _all_finite(huge)
    for a, b in zip(jax.tree.leaves(huge), jax.tree.leaves(small), strict=True):
        if jnp.issubdtype(a.dtype, jnp.inexact) and a.shape == METHODS.get(name).center(huge).shape:
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-6)


def test_cmaes_sample_at_the_mean_is_not_a_nan_update():
    """Found here: a sample exactly at the mean with a negative (active) weight made Eq. 46's
    w·n/‖C^{-1/2}y‖² · y yᵀ = −inf · 0 = NaN (w·n/tiny overflows once |w|·n > 4), and the
    whole update was rejected."""
    worst_at_mean = lambda x: sphere(x).at[0].set(1e3)  # noqa: E731  (ranked last: the most negative weight)
    state, metrics = _one_tell("cmaes", worst_at_mean, lambda x, mean: x.at[0].set(mean), n=10)
    assert int(metrics["rejected"]) == 0 and _all_finite(state)
    assert not np.array_equal(np.asarray(state.mean), np.full(10, 2.0))


@functools.cache
def step_based_program(name: str):
    """``(key, scale) -> SearchResult, injected (G,)``: the step-based method on
    ``tests/search/test_methods.py``'s bandit (its settings), a random 5–20 % of the episodes with
    a +inf cost and NaN step costs, every cost times ``scale``."""
    from tests.search import test_methods as tm

    method, config, params, s = tm._make(name, "quadratic", tm.N)
    evaluate = tm._evaluate(name, "quadratic", s)

    def run(key, scale):
        def poisoned(key, samples):
            k_eval, k_rate, k_bad = jax.random.split(key, 3)
            record = evaluate(k_eval, samples)
            rate = jax.random.uniform(k_rate, (), minval=0.05, maxval=0.2)
            bad = jax.random.uniform(k_bad, (samples.shape[0],)) < rate
            return record.replace(
                cost=jnp.where(bad, jnp.inf, scale * record.cost),
                step_costs=jnp.where(bad[:, None], jnp.nan, scale * record.step_costs),
            )

        return base.run(key, method, poisoned, tm.X0, config, params, s["generations"])

    return method, tm.quadratic, tm.X0, jit(run)


@pytest.mark.parametrize("name", [n for n in METHODS.names() if METHODS.get(n).evaluation == "rollouts"])
def test_step_based_methods_learn_past_infinite_episodes_at_any_cost_scale(name, record_property):
    """Found here: REINFORCE's and eNAC's cost standardisation squared costs ~1e36 to inf, so the
    normalised costs were 0 and the search silently stood still; the std is now taken in units
    of an exact power of two."""
    method, quadratic, x0, run = step_based_program(name)
    for scale in (1.0, 1e36):
        result = run(jax.random.PRNGKey(0), jnp.float32(scale))
        assert _all_finite(result.state) and int(np.asarray(result.metrics["nonfinite"]).sum()) > 0
        counted = np.asarray(result.metrics["nonfinite"]).sum()  # the injected episodes are those the method counts
        _record(record_property, f"{name}, cost scale {scale:g}", None, counted, None)
        assert int(np.asarray(result.metrics["rejected"]).sum()) == 0
        assert float(quadratic(method.center(result.state)) / quadratic(x0)) < 0.1, (name, scale)


# ---------------------------------------------------------------------------------------
# regression: GP targets that are inf, LWR queries far from all data


def _data():
    x = jax.random.uniform(jax.random.PRNGKey(0), (16, 2))
    return x, jnp.sin(3 * x[:, 0]) + x[:, 1]


FAR = jnp.array([[0.5, 0.5], [30.0, 30.0], [1e20, -1e20], [3e38, 3e38]])


def test_gp_drops_infinite_targets_under_jit(record_property):
    """Found here: inside ``jit`` (where ``condition`` cannot refuse them) one inf target made every
    prediction NaN, and ``add`` of an inf target poisoned the state for good; such rows are
    dropped now (``condition``: the finite rows in order, count reduced; ``add``: unchanged)."""
    from mpjax.regression import gp

    x, y = _data()
    bad = jnp.zeros(16, bool).at[jnp.array([2, 7, 11])].set(True)  # 19 % of the targets
    params = gp.make_params(2, lengthscale=0.3, signal_var=1.0, noise_var=1e-2)

    @jit
    def predictions(x, y, count):
        state = gp.condition(gp.Config(n_dims=2, capacity=16), params, x, y, count)
        return gp.predict(state, FAR), state.count

    poisoned = predictions(x, jnp.where(bad, jnp.inf, y), 16)
    order = jnp.argsort(bad, stable=True)  # the 13 good rows first, in order: the GP of them alone
    clean = predictions(x[order], y[order], 13)
    assert int(poisoned[1]) == 13
    _record(record_property, "GP condition, inf targets", 3, 16 - int(poisoned[1]), 16)
    for a, b in zip(poisoned[0], clean[0], strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-6)
    for update in gp.UPDATES:
        config = gp.Config(n_dims=2, capacity=16, update=update)

        @jit
        def add_inf(x, y, config=config):
            start = gp.condition(config, params, x, y, 8)
            return start, gp.add(config, start, x[8], jnp.float32(jnp.inf))

        start, after = add_inf(x, y)
        for a, b in zip(jax.tree.leaves(after), jax.tree.leaves(start), strict=True):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_lwr_queries_and_samples_far_from_all_data_predict_zero():
    """Found here: a query at 3e38 predicted NaN (|q − c|²_D overflowed: inf − inf in the kernel,
    0 · inf in the moments' shift), and one such sample made its data block's predictions wrong."""
    from mpjax.regression import lwr

    x, y = _data()
    for centering in lwr.CENTERINGS:
        config = lwr.Config(n_inputs=2, query_chunk=4, data_chunk=4, centering=centering)
        params = lwr.default_params(config, bandwidth=0.5)
        fit = lwr.fit(config, params, x, y, FAR)
        assert _all_finite(fit)
        np.testing.assert_array_equal(np.asarray(fit.value[1:]), 0.0)
        np.testing.assert_array_equal(np.asarray(fit.jacobian[1:]), 0.0)
        near = lwr.fit(config, params, x, y, FAR[:1])  # the far queries of its chunk change nothing
        np.testing.assert_allclose(np.asarray(fit.value[0]), np.asarray(near.value[0]), rtol=1e-5)
        assert float(near.weight_sum[0]) > 1.0
        far_sample = lwr.fit(config, params, x.at[5].set(jnp.array([3e38, -3e38])), y, FAR[:1])
        without = lwr.fit(config, params, jnp.delete(x, 5, axis=0), jnp.delete(y, 5), FAR[:1])
        np.testing.assert_allclose(np.asarray(far_sample.value), np.asarray(without.value), rtol=1e-5)


# ---------------------------------------------------------------------------------------
# LAWER / FQI: NaN and inf rewards and successors


def test_lawer_iterations_leave_out_nonfinite_transitions_and_learn_from_the_rest(record_property):
    """Found here: one NaN or inf reward made every LAWER value NaN (600 of 600 non-finite), and
    NaN successors biased the values through the worst-value replacement; such rows are now
    dropped before the fit (``fqi.drop_nonfinite``, metric ``n_dropped``), so the fit equals
    the fit without them."""
    from mpjax.value import fqi, lawer

    rng = np.random.default_rng(0)
    n = 240
    s = rng.uniform(-1, 1, (n, 2)).astype(np.float32)
    a = rng.uniform(-1, 1, (n, 1)).astype(np.float32)
    s_next = np.clip(s + 0.2 * np.concatenate([s[:, 1:], a], axis=1), -1, 1)
    r = -(s**2).sum(1) - 0.1 * a[:, 0] ** 2
    bad = rng.uniform(size=n) < rng.uniform(0.05, 0.2)
    poison = np.array([np.nan, np.inf, -np.inf], np.float32)[rng.integers(0, 3, n)]
    which = rng.integers(0, 2, n).astype(bool)  # the reward, or the successor state
    r_bad = np.where(bad & which, poison, r)
    s_next_bad = np.where((bad & ~which)[:, None], np.nan, s_next)
    config = lawer.Config(n_iterations=15)
    params = lawer.default_params(config, [3.0, 3.0], [2.0], -1.0, 1.0)
    poisoned = lawer.fit(config, params, fqi.make_transitions(s, a, r_bad, s_next_bad))
    without = lawer.fit(config, params, fqi.make_transitions(s, a, r, s_next, valid=~bad))
    assert _all_finite(poisoned)
    assert np.all(np.asarray(poisoned.metrics["n_dropped"]) == bad.sum()) and bad.sum() > 0
    _record(record_property, "LAWER, NaN/inf rewards and successors", bad.sum(), poisoned.metrics["n_dropped"][-1], n)
    np.testing.assert_allclose(np.asarray(poisoned.v_s)[~bad], np.asarray(without.v_s)[~bad], rtol=1e-4, atol=1e-4)
    assert int(np.asarray(poisoned.metrics["n_nonfinite"]).sum()) == 0


def test_generic_fqi_leaves_out_nonfinite_transitions():
    from mpjax.value import fqi

    rng = np.random.default_rng(1)
    n = 50
    s = rng.uniform(-1, 1, (n, 1)).astype(np.float32)
    r = rng.uniform(-1, 0, n).astype(np.float32)
    bad = np.arange(n) % 7 == 3  # 14 %
    t_bad = fqi.make_transitions(s, s, np.where(bad, np.inf, r), np.where(bad[:, None], np.nan, s))
    t_without = fqi.make_transitions(s, s, r, s, valid=~bad)

    def fit_q(x, y, valid):  # the constant model: the mean target of the valid rows
        return jnp.sum(jnp.where(valid, y, 0.0)) / jnp.sum(valid)

    def greedy(model, s_next):
        return jnp.full((s_next.shape[0],), model)

    for host in (False, True):
        runs = [
            fqi.fitted_q_iteration(fit_q, greedy, t, 5, fqi.discount_factors(t, 0.9), host=host)
            for t in (t_bad, t_without)
        ]
        assert np.isfinite(float(runs[0].model))
        np.testing.assert_allclose(float(runs[0].model), float(runs[1].model), rtol=1e-6)
        assert list(np.asarray(runs[0].metrics["n_dropped"])) == [bad.sum()] * 5


# ---------------------------------------------------------------------------------------
# CGB decisions and VIP updates


def test_cgb_decisions_stay_finite_and_find_the_peak_past_nonfinite_rewards(record_property):
    """20 jitted CGB decisions on a 1-D bump, a random 5–20 % of the rewards NaN/±inf: each is
    stored as ``nonfinite_reward`` and counted, and the decisions still climb to the peak."""
    from mpjax.grasping import cgb

    trials = 20
    config = cgb.Config(n_dims=1, capacity=trials + 2)
    params = cgb.default_params(config, 0.0, 1.0, lengthscale=0.15, noise_var=1e-2)

    def reward(x):
        return jnp.exp(-((x[0] - 0.7) ** 2) / 0.02)

    def run(key):
        starts = jnp.array([[0.2], [0.5]])
        state = cgb.init(config, params, starts, jax.vmap(reward)(starts))
        k_rate, key = jax.random.split(key)
        rate = jax.random.uniform(k_rate, (), minval=0.05, maxval=0.2)

        def decide(state, key):
            k_ask, k_bad, k_kind = jax.random.split(key, 3)
            action, _ = cgb.ask(k_ask, config, params, state)
            bad = jax.random.uniform(k_bad) < rate
            poison = jnp.array([jnp.nan, jnp.inf, -jnp.inf])[jax.random.randint(k_kind, (), 0, 3)]
            state = cgb.tell(config, params, state, action, jnp.where(bad, poison, reward(action)))
            return state, (action, reward(action), bad)

        return jax.lax.scan(decide, state, jax.random.split(key, trials))

    state, (actions, rewards, bad) = jit(run)(jax.random.PRNGKey(0))
    assert _all_finite(state) and np.all(np.isfinite(np.asarray(actions)))
    assert int(state.nonfinite) == int(bad.sum()) > 0
    _record(record_property, "CGB decisions, NaN/inf rewards", bad.sum(), state.nonfinite, trials)
    assert float(rewards[-5:].mean()) > 0.95  # found the peak at 0.7 (the start points score ≤ 0.73)


def test_vip_updates_stay_finite_count_and_learn_past_nonfinite_costs_at_any_scale(record_property):
    """VIP's estimate from a history with a random 5–20 % of NaN/±inf costs: finite, counted, and
    better than the history's average sample; found here: at costs ~1e36 the cost model's
    covariance overflowed (its squares) and the estimate ignored the costs — it now works in
    units of an exact power of two, giving the estimate of the same costs at scale 1."""
    from mpjax.search import contextual, vip

    config = vip.Config(
        situation_dim=1, param_dim=2, capacity=40, outer_iterations=2, inner_iterations=2, line_search=4
    )
    params = vip.default_params(config)
    rng = np.random.default_rng(3)
    s = rng.uniform(0, 1, (40, 1)).astype(np.float32)
    w = rng.uniform(0, 1, (40, 2)).astype(np.float32)
    costs = 50 * np.sum((w - np.concatenate([s, 1 - s], 1)) ** 2, axis=1)
    bad = np.zeros(40, bool)
    bad[rng.choice(40, rng.integers(2, 9), replace=False)] = True  # 5–20 % of the 40
    poisoned = np.where(bad, np.array([np.nan, np.inf, -np.inf], np.float32)[rng.integers(0, 3, 40)], costs)

    @jit
    def estimate(scale):
        history = contextual.append(vip.empty_history(config), s, w, scale * poisoned)
        return vip.update(history, jnp.array([0.5]), config, params)

    (small, m_small), (huge, m_huge) = estimate(jnp.float32(1.0)), estimate(jnp.float32(1e36))
    assert _all_finite(small) and _all_finite(huge)
    assert int(m_small["nonfinite"]) == int(m_huge["nonfinite"]) == int(bad.sum()) > 0
    _record(
        record_property,
        "VIP update, NaN/inf costs (scales 1 and 1e36)",
        2 * bad.sum(),
        2 * int(m_small["nonfinite"]),
        80,
    )
    target = np.array([0.5, 0.5])  # w*(0.5)
    assert np.sum((np.asarray(small.mean) - target) ** 2) < 0.5 * np.mean(np.sum((w - target) ** 2, axis=1))
    np.testing.assert_allclose(np.asarray(huge.mean), np.asarray(small.mean), rtol=1e-3, atol=1e-4)


# ---------------------------------------------------------------------------------------
# PMP generations on dynamics that blow up


def test_pmp_generations_learn_past_episodes_whose_dynamics_turn_nan(record_property):
    """PMP-CMA on the via-point task whose executed dynamics turn NaN at a random step of a random
    5–20 % of the episodes (the planner's model stays clean): those samples cost +inf, are counted
    as ``nonfinite`` and rank worst; CMA's state stays finite and the best cost falls."""
    from mpjax._struct import pytree_dataclass
    from mpjax.planning import aico, pmp
    from mpjax.search import cmaes
    from tasks import registry
    from tasks.via_point import ViaPoint

    config = pmp.Config(n_state=2, n_control=1, n_steps=50, dt=0.01)
    episode_rate = float(np.random.default_rng(0).uniform(0.05, 0.2))
    step_rate = 1.0 - (1.0 - episode_rate) ** (1.0 / config.n_steps)

    @pytree_dataclass
    class BlowingUp(ViaPoint):
        def applied_control(self, key, u):
            k_noise, k_nan = jax.random.split(key)
            u = super().applied_control(k_noise, u)
            return jnp.where(jax.random.uniform(k_nan) < step_rate, jnp.nan, u)

    clean = registry.make("via-point")
    task = BlowingUp(config=clean.config, params=clean.params)
    dynamics = lambda x, u: clean.advance(clean.derivative, x, u)  # noqa: E731
    bounds = pmp.via_point_task_bounds(config)
    evaluate = pmp.make_evaluate(task, config, bounds, aico.Config(), aico.default_params(2), dynamics, n_rollouts=2)
    problem = pmp.Problem(x0=jnp.zeros(2), final_state=jnp.array([1.0, 0.0]), limits=None)
    method = base.METHODS.get("cmaes")
    cma_config = cmaes.Config(n=config.n_search, popsize=8)
    params = cmaes.default_params(cma_config, sigma0=0.1)
    box = base.make_bounds(0.0, 1.0, n=config.n_search)

    @jit
    def run(key):
        def objective(k, z):
            return evaluate(k, z, problem)[0]

        return base.run(key, method, objective, jnp.full(config.n_search, 0.5), cma_config, params, 6, bounds=box)

    result = run(jax.random.PRNGKey(0))
    nonfinite = np.asarray(result.metrics["nonfinite"])
    assert nonfinite.sum() > 0 and _all_finite(result.state)
    _record(record_property, "PMP-CMA generations, NaN dynamics", None, nonfinite.sum(), 6 * 8)
    best = np.asarray(result.metrics["best_f"])
    assert np.all(np.isfinite(best)) and best[-1] < best[0]
