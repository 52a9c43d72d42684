"""Planning movement primitives (mpjax.planning.pmp): θ layout, the via-point cost, evaluation."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mpjax.planning import aico, pmp
from tasks import registry

VIA = pmp.Config(n_state=2, n_control=1, n_steps=50, dt=0.01)
BAL = pmp.Config(n_state=8, n_control=4, n_steps=500, dt=0.01)


def _table_8_1(cfg=VIA):
    return pmp.make_theta(cfg, 0.3, -0.2, [[5.0, 0.0], [5.0, 4.0]], [[-2.3], [-2.3]])


def test_parameter_counts_match_the_thesis():
    assert VIA.n_search == 8  # 1 + 1 + 2 + 1 + 2 + 1
    assert BAL.n_search == 29  # 1 + 4 + 8 + 4 + 8 + 4


def test_vector_and_normalised_round_trips():
    theta = _table_8_1()
    v = pmp.to_vector(theta)
    back = pmp.from_vector(VIA, v)
    for name in ("durations", "via_points", "log_r", "log_h"):
        np.testing.assert_allclose(np.asarray(getattr(back, name)), np.asarray(getattr(theta, name)))
    bounds = pmp.via_point_task_bounds(VIA)
    z = pmp.to_normalized(VIA, bounds, theta)
    assert np.all((np.asarray(z) >= 0) & (np.asarray(z) <= 1))  # Table 8.1's θ lies inside Table 8.4's box
    np.testing.assert_allclose(np.asarray(pmp.to_vector(pmp.from_normalized(VIA, bounds, z))), np.asarray(v), rtol=1e-5)
    # the bounds raveled once into a linear mpjax.params.Box: the same map, bit for bit low + z (high − low)
    box = pmp.unit_box(bounds)
    lo, hi = pmp.to_vector(bounds.low), pmp.to_vector(bounds.high)
    np.testing.assert_array_equal(pmp.to_vector(pmp.from_normalized(VIA, box, z)), lo + z * (hi - lo))
    np.testing.assert_array_equal(pmp.to_normalized(VIA, box, theta), z)
    assert pmp.theta_layout(VIA).size == VIA.n_search and pmp.from_vector(VIA, v).log_r.shape == (2, 2)
    pinned = pmp.Bounds(low=bounds.low, high=bounds.low)  # a degenerate box: z = 0
    np.testing.assert_array_equal(pmp.to_normalized(VIA, pinned, theta), np.zeros(VIA.n_search))


def test_bounds_are_table_8_4_in_log10():
    b = pmp.via_point_task_bounds(VIA)
    np.testing.assert_allclose(np.asarray(b.low.log_r[0]), [0.0, -6.0])
    np.testing.assert_allclose(np.asarray(b.high.log_r[1]), [6.0, 4.0])
    np.testing.assert_allclose(np.asarray(b.low.log_h), -4.0)
    np.testing.assert_allclose(np.asarray(b.high.durations), 0.4, rtol=1e-6)


def test_via_point_cost_reproduces_the_extrinsic_weights():
    """Table 8.1's θ: 10⁵ on the via-point position at t_v, 0.005 on u², R·dt in between."""
    theta = _table_8_1()
    cost = pmp.make_cost(VIA, theta, jnp.array([1.0, 0.0]))
    assert np.asarray(pmp.phase_steps(VIA, theta)).tolist() == [30, 50]
    at_via = float(cost(jnp.array([0.8, 0.0]), jnp.zeros(1), jnp.asarray(30)))  # error 1 at g[1] = −0.2
    between = float(cost(jnp.array([0.8, 0.0]), jnp.zeros(1), jnp.asarray(10)))
    control = float(cost(jnp.array([-0.2, 0.0]), jnp.ones(1), jnp.asarray(10)))
    final = float(cost(jnp.array([1.0, 1.0]), jnp.zeros(1), jnp.asarray(50)))  # velocity error 1 at T
    assert at_via == pytest.approx(1e5, rel=1e-5)
    assert between == pytest.approx(1e5 * VIA.dt, rel=1e-5)
    assert control == pytest.approx(10**-2.3, rel=1e-5)
    assert final == pytest.approx(1e4, rel=1e-5)
    literal = pmp.make_cost(pmp.Config(2, 1, 50, 0.01, state_weighting="literal"), theta, jnp.array([1.0, 0.0]))
    assert float(literal(jnp.array([0.8, 0.0]), jnp.zeros(1), jnp.asarray(30))) == pytest.approx(1e7, rel=1e-5)
    # explicit (in-phase, via-point) factors, the reproduction's sweep of readings: 0 in phase leaves u² only
    scaled = pmp.make_cost(VIA, theta, jnp.array([1.0, 0.0]), state_scales=(0.0, 2.0))
    assert float(scaled(jnp.array([0.8, 0.0]), jnp.zeros(1), jnp.asarray(30))) == pytest.approx(2e5, rel=1e-5)
    assert float(scaled(jnp.array([0.8, 0.0]), jnp.ones(1), jnp.asarray(10))) == pytest.approx(10**-2.3, rel=1e-5)


def test_plan_passes_the_via_point_and_the_evaluation_compiles_once():
    task = registry.make("via-point", control_noise_std=0.0)
    dynamics = lambda x, u: task.advance(task.derivative, x, u)  # noqa: E731
    bounds = pmp.via_point_task_bounds(VIA)
    # Table 8.1's first phase with the final phase the reproduction's search picks.
    theta = pmp.make_theta(VIA, 0.3, -0.2, [[5.0, 0.0], [4.4, 2.23]], [[-2.3], [-2.82]])
    plan = pmp.plan(VIA, aico.Config(), aico.default_params(2), theta, dynamics, jnp.zeros(2), jnp.array([1.0, 0]))
    assert bool(plan.converged)
    assert abs(float(plan.states[30, 0]) + 0.2) < 0.05 and abs(float(plan.states[50, 0]) - 1.0) < 0.05
    ev = pmp.make_evaluate(task, VIA, bounds, aico.Config(), aico.default_params(2), dynamics, n_rollouts=2)
    problem = pmp.Problem(x0=jnp.zeros(2), final_state=jnp.array([1.0, 0.0]), limits=None)
    fn = jax.jit(lambda k, z: ev(k, z, problem)[0])
    z = jnp.stack([pmp.to_normalized(VIA, bounds, theta), jnp.full(8, 0.5)])
    costs = np.asarray(fn(jax.random.PRNGKey(0), z))
    assert costs.shape == (2,) and np.all(np.isfinite(costs))
    assert costs[0] < costs[1]  # the hand-set θ beats the box centre
    fn(jax.random.PRNGKey(1), z + 0.01)
    assert fn._cache_size() == 1


def test_bad_input_raises():
    with pytest.raises(ValueError, match="n_state"):
        pmp.Config(n_state=3, n_control=1, n_steps=10, dt=0.1)
    with pytest.raises(ValueError, match="state_weighting"):
        pmp.Config(2, 1, 10, 0.1, state_weighting="both")
    with pytest.raises(ValueError, match="via_points"):
        pmp.make_theta(VIA, 0.3, [[0.1, 0.2]], 0.0, 0.0)
    with pytest.raises(ValueError, match="duration bounds"):
        pmp.make_bounds(VIA, (0.4, 0.1), (-1, 1), ([1, 1], [2, 2]), (1, 2))
    with pytest.raises(ValueError, match="vector has shape"):
        pmp.from_vector(VIA, jnp.zeros(7))
    task = registry.make("via-point")
    with pytest.raises(ValueError, match="dt"):
        pmp.make_evaluate(
            task,
            pmp.Config(2, 1, 50, 0.02),
            pmp.via_point_task_bounds(VIA),
            aico.Config(),
            aico.default_params(2),
            None,
        )
    with pytest.raises(ValueError, match="n_rollouts"):
        pmp.make_evaluate(task, VIA, pmp.via_point_task_bounds(VIA), aico.Config(), aico.default_params(2), None, 0)
    with pytest.raises(ValueError, match="plan_batching"):
        pmp.make_evaluate(
            task, VIA, pmp.via_point_task_bounds(VIA), aico.Config(), aico.default_params(2), None, plan_batching="all"
        )


def test_one_cma_generation_is_one_compiled_call():
    """sample λ θ → AICO plans → noisy rollouts → costs → CMA update: jitted once, reused every generation."""
    from mpjax.search import base, cmaes

    task = registry.make("via-point")
    dynamics = lambda x, u: task.advance(task.derivative, x, u)  # noqa: E731
    bounds = pmp.via_point_task_bounds(VIA)
    ev = pmp.make_evaluate(task, VIA, bounds, aico.Config(), aico.default_params(2), dynamics, n_rollouts=3)
    problem = pmp.Problem(x0=jnp.zeros(2), final_state=jnp.array([1.0, 0.0]), limits=None)
    method = base.METHODS.get("cmaes")
    cfg = cmaes.Config(n=VIA.n_search, popsize=6)
    params = cmaes.default_params(cfg, sigma0=0.1)
    box = base.make_bounds(0.0, 1.0, n=VIA.n_search)

    def one(carry, key):
        return base.generation(key, method, lambda k, z: ev(k, z, problem)[0], cfg, params, carry, bounds=box)

    step = jax.jit(jax.vmap(one))  # two trials per call
    carry = jax.vmap(lambda k: base.start(k, method, jnp.full(VIA.n_search, 0.5), cfg, params))(
        jax.random.split(jax.random.PRNGKey(0), 2)
    )
    for g in range(3):
        carry, metrics = step(carry, jax.random.split(jax.random.PRNGKey(g + 1), 2))
    assert step._cache_size() == 1
    assert np.asarray(metrics["evaluations"]).tolist() == [18, 18]
    assert np.all(np.isfinite(np.asarray(metrics["best_f"])))
