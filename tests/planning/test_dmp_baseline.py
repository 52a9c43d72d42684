"""The Ch. 8 DMP baseline: setup, θ ↔ z, tracking policy, evaluate (jit, vmap, NaN), CMA and PI² learn."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mpjax import rollout as ro
from mpjax.planning import dmp_baseline as db
from mpjax.primitives import dmp, splines, tracking
from mpjax.search import base, cmaes, pi2, step_based
from tasks import dmp_presets, registry

KEY = jax.random.PRNGKey(0)
# Eager DMP solves dispatch (and compile) op by op; one compiled call each is faster.
policy_params = jax.jit(db.policy_params, static_argnums=0)
desired_trajectory = jax.jit(db.desired_trajectory, static_argnums=0)
step_aux = jax.jit(db.step_aux, static_argnums=0)
population_params = jax.jit(jax.vmap(db.policy_params, in_axes=(None, None, 0)), static_argnums=0)


def run_search(method, evaluate, key, mean, config, params, n_generations, bounds):
    """``base.run`` under jit."""
    return jax.jit(lambda k: base.run(k, method, evaluate, mean, config, params, n_generations, bounds=bounds))(key)


@functools.cache
def via(noise: bool = False, centers: str = "phase"):
    task = registry.make("via-point", **({} if noise else {"control_noise_std": 0.0}))
    config, params = dmp_presets.via_point_setup(task, centers=centers)
    return task, config, params


@functools.cache
def balance(horizon: int = 40):
    task = registry.make("balance-4link", horizon=horizon)
    config, params = dmp_presets.balance_4link_setup(task)
    return task, config, params


@functools.cache
def deterministic_cost(centers: str = "phase"):
    """jit(evaluate) of θ (not z) on the noise-free via-point task."""
    task, config, params = via(False, centers)
    return jax.jit(db.make_evaluate(task, config, params, 1, normalized=False))


# ---------------------------------------------------------------------------------------------
# Setup and the parameter map


def test_setup_sizes_presets_and_bounds():
    _, config, params = via()
    assert config.n_params == 12 and config.controller == "acceleration" and not config.feedforward
    assert (config.dmp.alpha_z, config.dmp.beta_z, config.dmp.alpha_x, config.dmp.n_basis) == (2.0, 0.9, 1.0, 10)
    assert (config.dmp.dt, config.dmp.n_steps, config.dmp.solver) == (0.01, 50, "linear")
    assert config.dmp.phase_end == pytest.approx(np.exp(-5.0))  # s(T) = exp(−α_s T / τ), T = 0.5, τ = 0.1
    assert config.dmp.overlap == db.OVERLAP == 0.5  # the baseline's choice, not dmp.Config's 0.8
    np.testing.assert_allclose(params.dmp.tau, 0.1)
    np.testing.assert_allclose(params.dmp.goal, [1.0])  # g_T
    np.testing.assert_allclose(params.dmp.y0, [0.0])
    assert params.model is None

    btask, bconfig, bparams = balance()
    assert bconfig.n_params == 48 and bconfig.controller == "constrained_id"
    assert bconfig.id_config == tracking.ConstrainedIDConfig(25, "newton")  # dmp_presets: why Newton
    assert (bconfig.dmp.alpha_z, bconfig.dmp.beta_z) == (5.0, 5.0)
    np.testing.assert_allclose(bparams.dmp.goal, np.zeros(4))
    np.testing.assert_allclose(bparams.dmp.tau, 1.0)
    assert bparams.model is btask.params.chain

    low, high = db.bounds(config)
    np.testing.assert_array_equal(low, [-100.0] * 10 + [0.0, 0.0])
    np.testing.assert_array_equal(high, [100.0] * 12)
    # PI²'s σ of w from the §8.5 exploration rates: 0.05 · 200 = 10 (via-point), 0.1 · 200 = 20 (balancing)
    assert db.pi2_sigma(config, dmp_presets.EXPLORATION_RATE_VIA_POINT) == 10.0
    assert db.pi2_sigma(bconfig, dmp_presets.EXPLORATION_RATE_BALANCE_4LINK) == 20.0


def test_make_setup_takes_the_constants_explicitly():
    """The task helper is make_setup with the task's preset and goal; overrides of the preset's
    fields (τ, α_s) enter the phase at the end of the grid."""
    task, config, params = via()
    direct = db.make_setup(task, dmp_presets.VIA_POINT, goal=task.params.final_goal)
    assert direct[0] == config
    for got, want in zip(jax.tree_util.tree_leaves(direct[1]), jax.tree_util.tree_leaves(params), strict=True):
        np.testing.assert_array_equal(got, want)
    slow, slow_params = db.make_setup(task, dmp_presets.VIA_POINT, goal=1.0, tau=0.25, alpha_x=2.0)
    assert slow.dmp.alpha_x == 2.0 and slow.dmp.phase_end == pytest.approx(np.exp(-2.0 * 0.5 / 0.25))
    np.testing.assert_allclose(slow_params.dmp.tau, 0.25)
    btask = balance()[0]
    acc, acc_params = db.make_setup(btask, dmp_presets.BALANCE_4LINK, goal=0.0)  # no model: a point mass per joint
    assert acc.controller == "acceleration" and acc_params.model is None


def test_normalized_map_roundtrip_and_initial_mean():
    _, config, _ = balance()
    z = jax.random.uniform(KEY, (3, config.n_params))
    theta = db.from_normalized(config, z)
    np.testing.assert_allclose(db.to_normalized(config, theta), z, atol=1e-6)
    w, kp, kv = db.split(config, db.from_normalized(config, db.initial_mean(config)))
    np.testing.assert_allclose(w, np.zeros((4, 10)), atol=1e-5)
    np.testing.assert_allclose(kp, np.full(4, 50.0))
    np.testing.assert_allclose(kv, np.full(4, 50.0))
    np.testing.assert_allclose(db.join(config, w, kp, kv), db.from_normalized(config, db.initial_mean(config)))
    # one box normaliser (mpjax.params), the affine map bit for bit: low + z (high − low)
    low, high = (jnp.asarray(b, jnp.float32) for b in db.bounds(config))
    np.testing.assert_array_equal(theta, low[None] + z * (high - low)[None])
    assert db.theta_box(config).log_scale == (False,) * 48 and db.theta_layout(config).size == 48
    bounds = db.search_bounds(config)
    np.testing.assert_array_equal(bounds.low, np.zeros(48))
    np.testing.assert_array_equal(bounds.high, np.ones(48))


# ---------------------------------------------------------------------------------------------
# Trajectory and policy


def test_trajectory_goal_feedforward_and_vmap():
    task, config, params = via()
    theta = db.from_normalized(config, jax.random.uniform(KEY, (4, 12)))
    batch = population_params(config, params, theta)
    assert batch.y.shape == (4, 51, 1) and batch.yd.shape == (4, 51, 1) and batch.ydd is None
    one = policy_params(config, params, theta[2])
    np.testing.assert_allclose(batch.y[2], one.y, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(one.y[0], [0.0], atol=1e-7)
    # Generalisation to a new goal changes the point attractor g: zero weights head for g.
    _, far = dmp_presets.via_point_setup(task, goal=1.5)
    y, _, _ = desired_trajectory(config, far, jnp.zeros((1, 10)))
    assert 1.3 < float(y[-1, 0]) < 1.55
    # Feed-forward ÿ agrees with the finite difference of ẏ.
    ff = config.replace(feedforward=True)
    y, yd, ydd = desired_trajectory(ff, params, theta[0, :10].reshape(1, 10))
    fd = (yd[2:] - yd[:-2]) / (2 * config.dmp.dt)
    scale = float(jnp.max(jnp.abs(ydd)))
    np.testing.assert_allclose(ydd[1:-1], fd, atol=0.05 * scale)


def test_policy_is_the_thesis_tracking_law():
    _, config, params = via()
    theta = db.join(config, jnp.linspace(-50.0, 50.0, 10).reshape(1, 10), 30.0, 7.0)
    tp = policy_params(config, params, theta)
    obs, t = jnp.array([0.3, -1.0]), jnp.asarray(17, jnp.int32)
    u = db.policy(config)(tp, obs, t, KEY)
    expected = 30.0 * (tp.y[17] - 0.3) + 7.0 * (tp.yd[17] + 1.0)  # u = q̈_des, no ÿ term
    np.testing.assert_allclose(u, expected, rtol=1e-5)


# ---------------------------------------------------------------------------------------------
# Evaluate


def test_evaluate_shapes_jit_no_recompile_and_nan():
    task, config, params = via(noise=True)
    evaluate = jax.jit(db.make_evaluate(task, config, params, n_rollouts=20))
    z = jnp.clip(db.initial_mean(config)[None] + 0.05 * jax.random.normal(KEY, (5, 12)), 0.0, 1.0)
    z = z.at[4, 3].set(jnp.nan)
    costs = evaluate(jax.random.PRNGKey(1), z)
    assert costs.shape == (5,)
    assert np.all(np.isfinite(costs[:4])) and costs[4] == np.inf  # a NaN θ costs +inf, not NaN
    again = evaluate(jax.random.PRNGKey(2), z + 0.0)
    assert evaluate._cache_size() == 1
    assert not np.allclose(costs[:4], again[:4])  # noisy task: another key, other rollouts
    # The mean over 20 rollouts is the mean of the population's episodes.
    theta = db.from_normalized(config, z[:1])
    pop = population_params(config, params, theta)
    keys = ro.episode_keys(jax.random.PRNGKey(1), 5 * 20).reshape(5, 20, 2)[:1]
    traj = ro.rollout_population(keys, task, db.policy(config), pop, record="summary", mesh=None)
    np.testing.assert_allclose(costs[0], -traj.episode_return.mean(), rtol=1e-5)


def test_imitated_dmp_tracked_with_high_gains_beats_zero_weights():
    # A smooth path through the via-point (−0.2 at 0.3 s) to g_T = 1 at rest, imitated (thesis §8.8
    # "best available" DMP). Ridge regression on time-spaced centres: the thesis' phase-spaced ones
    # leave only two centres for t > 0.2 s and cannot represent the late via-point (see below).
    _, config, params = via(False, "time")
    spline = splines.fit_spline(jnp.array([0.0, 0.3, 0.5]), jnp.array([[0.0], [-0.2], [1.0]]), "clamped")
    demo = splines.evaluate(spline, jnp.arange(51) * 0.01)[0]
    fitted = dmp.imitate(config.dmp, demo, tau=params.dmp.tau, method="ridge")
    theta = jnp.stack(
        [db.join(config, fitted.weights, 100.0, 100.0), db.join(config, jnp.zeros((1, 10)), 100.0, 100.0)]
    )
    imitated, zero = np.asarray(deterministic_cost("time")(KEY, theta))
    assert np.isfinite(imitated) and imitated < 0.15 * zero, (imitated, zero)
    assert zero > 5e4  # the point attractor misses the via-point by ~1


def test_short_cma_run_decreases_cost():
    task, config, params = via()
    evaluate = db.make_evaluate(task, config, params)
    cc = cmaes.Config(n=config.n_params)
    cp = cmaes.default_params(cc, sigma0=dmp_presets.EXPLORATION_RATE_VIA_POINT)
    result = run_search(
        cmaes.METHOD, evaluate, jax.random.PRNGKey(3), db.initial_mean(config), cc, cp, 40, db.search_bounds(config)
    )
    mean_f = np.asarray(result.metrics["mean_f"])
    assert mean_f[-5:].mean() < 0.25 * mean_f[:3].mean(), mean_f  # measured 0.10–0.15 over 5 seeds
    assert float(result.best_f) < 2e4  # the zero-weight DMP costs ~9.5e4
    assert np.all((np.asarray(result.best_x) >= 0) & (np.asarray(result.best_x) <= 1))


# ---------------------------------------------------------------------------------------------
# PI²


def test_pi2_features_are_the_jacobian_of_the_tracking_law():
    _, config, params = via()
    aux = step_aux(config, params, 100.0, 20.0)
    assert aux.features.shape == (51, 1, 10) and aux.offset.shape == (51, 1)
    w = jnp.linspace(-30.0, 60.0, 10)
    obs, t = jnp.array([0.1, 0.4]), jnp.asarray(23, jnp.int32)
    feats, k = db.pi2_policy(config).features(aux, obs, t)
    tp = policy_params(config, params, db.join(config, w.reshape(1, 10), 100.0, 20.0))
    u = db.policy(config)(tp, obs, t, KEY)
    np.testing.assert_allclose(feats @ w + k, u, rtol=1e-4, atol=1e-3)
    # With episode-held parameter noise a rollout is the tracked DMP with weights w + ε.
    pp = step_based.PolicyParams(weights=w, sigma=jnp.full((10,), 5.0), key=jax.random.PRNGKey(7), aux=aux)
    action, extras = db.pi2_policy(config)(pp, obs, t, KEY)
    tp_eps = policy_params(config, params, db.join(config, (w + extras["noise"]).reshape(1, 10), 100.0, 20.0))
    np.testing.assert_allclose(action, db.policy(config)(tp_eps, obs, t, KEY), rtol=1e-4, atol=1e-3)


def test_short_pi2_run_decreases_cost():
    task, config, params = via()
    sigma = db.pi2_sigma(config, dmp_presets.EXPLORATION_RATE_VIA_POINT)  # σ = 0.05 · 200 = 10
    evaluate = db.make_pi2_evaluate(task, config, params, sigma)  # gains 100 / 20
    pc = pi2.Config(n=config.n_weights, popsize=10)
    mean = db.pi2_initial_mean(config)
    result = run_search(
        pi2.METHOD, evaluate, jax.random.PRNGKey(4), mean, pc, pi2.default_params(pc), 40, db.weight_bounds(config)
    )
    w = pi2.center(result.state)
    theta = jnp.stack(
        [db.join(config, w.reshape(1, 10), *db.PI2_GAINS), db.join(config, jnp.zeros((1, 10)), *db.PI2_GAINS)]
    )
    learned, start = np.asarray(deterministic_cost()(KEY, theta))
    assert learned < 0.5 * start, (learned, start)  # measured 0.14–0.22 over 5 seeds


# ---------------------------------------------------------------------------------------------
# Balance-4link: constrained inverse dynamics with the true model


def test_balance_evaluate_and_torque_limits():
    task, config, params = balance()
    z = jnp.concatenate([db.initial_mean(config)[None], jax.random.uniform(KEY, (2, 48))])
    costs = jax.jit(db.make_evaluate(task, config, params, n_rollouts=2))(KEY, z)
    assert costs.shape == (3,) and np.all(np.isfinite(costs)) and np.all(costs > 0)

    limit = np.asarray(task.params.chain.torque_limit)
    tp = policy_params(config, params, db.from_normalized(config, z[1]))
    keys = jax.random.split(jax.random.PRNGKey(5), 3)
    q = jax.vmap(lambda k: jax.random.uniform(k, (4,), minval=-0.5, maxval=0.5))(keys)
    obs = jnp.concatenate([q, 3.0 * q[:, ::-1], jnp.full((3, 1), 25.0)], axis=1)  # [q, q̇, F]
    u = jax.jit(jax.vmap(lambda o: db.policy(config)(tp, o, jnp.asarray(3, jnp.int32), KEY)))(obs)
    assert np.all(np.abs(np.asarray(u)) <= limit[None, :] * (1 + 1e-6))
    assert np.any(np.abs(np.asarray(u)) >= limit[None, :] * (1 - 1e-6))  # the limits do bind here

    # PI² on the chain: the tracked DMP through constrained ID, a record of E rollouts.
    # (one compiled call: eagerly, the ops around the rollout dispatch one by one)
    record = jax.jit(db.make_pi2_evaluate(task, config, params, 20.0, horizon=10))(KEY, jnp.zeros((3, 40)))
    assert record.features.shape == (3, 10, 4, 40) and record.cost.shape == (3,)
    assert np.all(np.isfinite(record.cost))


# ---------------------------------------------------------------------------------------------
# Bad input


def test_bad_input():
    task, config, params = via()
    evaluate = db.make_evaluate(task, config, params)
    with pytest.raises(ValueError, match=r"samples have shape \(2, 11\); expected \(λ, 12\)"):
        evaluate(KEY, jnp.zeros((2, 11)))
    for n in (0, -1, 2.5, True):
        with pytest.raises(ValueError, match="n_rollouts"):
            db.make_evaluate(task, config, params, n_rollouts=n)
    with pytest.raises(ValueError, match=r"theta has shape \(13,\)"):
        db.split(config, jnp.zeros(13))
    with pytest.raises(ValueError, match=r"z has shape \(3, 5\)"):
        db.from_normalized(config, jnp.zeros((3, 5)))
    with pytest.raises(ValueError, match="controller='pid' is not known; allowed: acceleration, constrained_id"):
        dmp_presets.via_point_setup(task, controller="pid")
    with pytest.raises(ValueError, match="controller='constrained_id' needs model="):
        dmp_presets.via_point_setup(task, controller="constrained_id")
    with pytest.raises(ValueError, match="model=str must be an nlink.ChainParams"):
        db.make_setup(task, dmp_presets.VIA_POINT, goal=1.0, model="chain")
    with pytest.raises(ValueError, match="centers='grid'"):
        dmp_presets.via_point_setup(task, centers="grid")
    with pytest.raises(ValueError, match="preset='via-point' must be a dmp.Preset"):
        db.make_setup(task, "via-point", goal=1.0)
    with pytest.raises(ValueError, match="task='pendulum-swingup' must be a via-point task"):
        dmp_presets.via_point_setup(registry.make("pendulum-swingup"))
    with pytest.raises(ValueError, match="task='via-point' must be a 4-link balancing task"):
        dmp_presets.balance_4link_setup(task)
    with pytest.raises(ValueError, match="exceeds the DMP trajectory"):
        db.make_evaluate(
            registry.make("via-point", horizon=50), dmp_presets.via_point_setup(task, horizon=20)[0], params
        )
    with pytest.raises(ValueError, match="must equal the task's dt"):
        db.make_evaluate(task, config.replace(dmp=config.dmp.replace(dt=0.02)), params)
    with pytest.raises(ValueError, match="action_dim=4"):
        db.make_evaluate(task, balance()[1], params)
    with pytest.raises(ValueError, match="sigma"):
        db.make_pi2_evaluate(task, config, params, sigma=0.0)
    with pytest.raises(ValueError, match="k_vel"):
        db.make_pi2_evaluate(task, config, params, 10.0, k_vel=-1.0)
    with pytest.raises(ValueError, match="exploration_rate=0.0 must be a finite number in"):
        db.pi2_sigma(config, 0.0)
    with pytest.raises(ValueError, match="dmp_baseline.Config.controller"):
        config.replace(controller="lqr")
