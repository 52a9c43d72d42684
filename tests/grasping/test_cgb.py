"""Continuum Gaussian Bandits: valid curvature bounds, monotone ascent, maxima, vmap, jit loop, bad input."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mpjax.grasping import cgb
from tests.conftest import float64

D, N = 2, 6
BOUNDS = ("posterior", "superposition")
STEPS = ("newton", "expand", "bound")  # "auto" is "newton" for d = 2


def _problem(seed, lengthscale=0.3, noise_var=1e-2, n=N, d=D, dtype=jnp.float64, bound="posterior", **config):
    rng = np.random.default_rng(seed)
    cfg = cgb.Config(n_dims=d, capacity=n, bound=bound, **config)
    params = cgb.default_params(cfg, 0.0, 1.0, dtype=dtype, lengthscale=lengthscale, noise_var=noise_var)
    x = rng.uniform(0.0, 1.0, (n, d))
    y = rng.uniform(0.0, 1.0, n)
    return cfg, params, cgb.init(cfg, params, x, y)


def _whitened(exploration):
    """M, μ, v as functions of (state, whitened action ξ = x/ℓ (d,))."""
    from mpjax.regression import gp

    def mv(state, xi):
        mean, var = gp.predict(state.gp, (xi * state.gp.params.lengthscale)[None])
        return mean[0], var[0]

    def merit(state, xi):
        mean, var = mv(state, xi)
        return mean + exploration * jnp.sqrt(var)

    return merit, lambda s, xi: mv(s, xi)[0], lambda s, xi: mv(s, xi)[1]


def _batched(f, order=2):
    d = jax.hessian(f, argnums=1) if order == 2 else jax.grad(f, argnums=1)
    return jax.jit(jax.vmap(d, (None, 0)))


@pytest.mark.parametrize("bound", BOUNDS)
def test_bounds_are_valid(bound):
    """u (and the part bounds) dominate the true Hessians (jax.hessian) on random points of the ball."""
    with float64():
        rng = np.random.default_rng(3)
        merit, mean, var = _whitened(1.0)
        hess_m, hess_mu, hess_v = (_batched(f) for f in (merit, mean, var))
        grad_v, var_b = _batched(var, 1), jax.jit(jax.vmap(var, (None, 0)))
        for seed in range(2):
            cfg, params, state = _problem(seed, bound=bound)
            mdl = cgb.model(cfg, params, state)
            ls = np.asarray(state.gp.params.lengthscale)
            radius = jnp.asarray(cfg.radii)
            for x in np.asarray(state.gp.x)[:3] + rng.normal(0, 0.02, (3, D)):
                _, _, v0, gv0, _, _, h0 = cgb._posterior(mdl, jnp.asarray(x), hessian=True)
                # the exact Hessian of step="newton" (∇²_ξ M)
                np.testing.assert_allclose(np.asarray(h0), np.asarray(hess_m(state, (x / ls)[None]))[0], atol=1e-8)
                b = cgb.bounds(cfg, mdl, jnp.asarray(x), v0, jnp.linalg.norm(gv0), radius)
                for k, r in enumerate(cfg.radii):
                    dirs = rng.normal(size=(64, D))
                    pts = x / ls + dirs / np.linalg.norm(dirs, axis=1, keepdims=True) * r * rng.uniform(0, 1, (64, 1))
                    h_m, h_mu = np.asarray(hess_m(state, pts)), np.asarray(hess_mu(state, pts))
                    norm_mu = np.abs(np.linalg.eigvalsh(h_mu)).max()
                    assert norm_mu <= float(b["q_mean"][k]) * (1 + 1e-9)
                    if bound == "posterior":  # one-sided: the downward curvature of M
                        assert np.max(np.linalg.eigvalsh(-h_m)) <= float(b["u"][k]) * (1 + 1e-9)
                    else:
                        assert np.abs(np.linalg.eigvalsh(h_m)).max() <= float(b["u"][k]) * (1 + 1e-9)
                        h_v = np.asarray(hess_v(state, pts))
                        assert np.abs(np.linalg.eigvalsh(h_v)).max() <= float(b["q_var"][k]) * (1 + 1e-9)
                        assert np.asarray(var_b(state, pts)).min() >= float(b["p_var"][k]) * (1 - 1e-9)
                        g_norm = np.linalg.norm(np.asarray(grad_v(state, pts)), axis=1).max()
                        assert g_norm <= float(b["g_var"][k]) * (1 + 1e-9)
            if bound == "posterior":  # the σ part is global: check far from the ball too
                pts = rng.uniform(-1, 2, (256, D)) / ls
                u_sigma = float(params.exploration) * math.sqrt(3 * float(state.gp.params.signal_var))
                u_mean = math.sqrt(3 * float(state.gp.params.signal_var)) * float(mdl.mean_norm)
                assert np.max(np.linalg.eigvalsh(-np.asarray(hess_m(state, pts)))) <= u_sigma + u_mean


_STEP = jax.jit(cgb.ascent_step, static_argnums=0)


@settings(max_examples=18, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 2**31 - 1),
    lengthscale=st.floats(0.1, 0.6),
    log_noise=st.floats(-6.0, -1.0),
    bound=st.sampled_from(BOUNDS),
    step=st.sampled_from(STEPS),
)
def test_every_step_increases_merit(seed, lengthscale, log_noise, bound, step):
    """Each step gains at least ½ u ‖Δ‖² ≥ 0 of the guaranteed step Δ (paper §2.5; the expanded and
    the Newton rules keep it: Δ is one of their candidates), random GPs, no acceptance test."""
    with float64():
        cfg, params, state = _problem(seed, lengthscale=lengthscale, noise_var=10.0**log_noise, bound=bound, step=step)
        mdl = cgb.model(cfg, params, state)
        rng = np.random.default_rng(seed)
        x = jnp.asarray(np.clip(np.asarray(state.gp.x[seed % N]) + rng.normal(0, 0.05, D), 0, 1))
        for _ in range(8):
            x, info = _STEP(cfg, mdl, x)
            gain = float(info["merit_new"]) - float(info["merit"])
            assert gain >= float(info["gain_bound"]) - 1e-12
            assert np.all((np.asarray(x) >= 0) & (np.asarray(x) <= 1))
            assert float(info["step"]) <= cfg.max_step * (1 + 1e-9)
            j = int(info["candidate"])
            assert 0 <= j < cfg.n_candidates
            if j < len(cfg.factors):
                assert float(info["factor"]) in cfg.factors
            else:  # a Newton candidate of step="newton"
                assert step == "newton" and float(info["factor"]) >= 0


@pytest.fixture(scope="module")
def bump():
    """A 2-D GP whose merit has one interior maximum (rewards of a bump on a grid); σ makes
    lower local maxima on the box faces, outside the data's hull."""
    g = np.linspace(0.05, 0.95, 5)
    x = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
    centre = np.array([0.62, 0.41])
    y = np.exp(-0.5 * np.sum((x - centre) ** 2, 1) / 0.2**2)
    cfg = cgb.Config(n_dims=2, capacity=25)
    params = cgb.default_params(cfg, 0.0, 1.0, lengthscale=0.25, noise_var=1e-2)
    state = cgb.init(cfg, params, x, y)
    merit = jax.jit(cgb.merit, static_argnums=0)
    gx = np.linspace(0, 1, 101)
    grid = np.stack(np.meshgrid(gx, gx, indexing="ij"), -1).reshape(-1, 2)
    coarse = grid[np.argmax(np.asarray(merit(cfg, params, state, grid)))]
    grid = coarse + (grid - 0.5) * 0.04  # refine: spacing 4e-4
    merits = np.asarray(merit(cfg, params, state, grid))
    return cfg, params, state, grid[np.argmax(merits)], merits.max()


def test_ascent_finds_the_single_maximum(bump):
    cfg, params, state, x_best, m_best = bump
    action, info = jax.jit(cgb.ask, static_argnums=1)(jax.random.key(0), cfg, params, state)
    assert np.linalg.norm(np.asarray(action) - x_best) < 2e-3
    assert float(info["merit"]) >= m_best - 1e-5
    assert int(info["n_maxima"]) >= 1 and int(info["nonfinite"]) == 0
    # every start of the bump's basin ends at the maximum; it beats every datum (spec §7.4)
    found = jax.jit(cgb.maxima, static_argnums=0)(cfg, params, state)
    xs = np.asarray(state.gp.x)
    inner = (xs[:, 0] > 0.1) & (xs[:, 1] < 0.9)  # the 16 data away from the faces x₀ = 0, x₁ = 1
    np.testing.assert_allclose(np.asarray(found.x)[inner], np.broadcast_to(action, (inner.sum(), 2)), atol=2e-3)
    assert np.all(np.asarray(found.merit)[~inner] < float(info["merit"]) - 0.5)
    assert float(info["merit"]) >= float(jnp.max(jax.jit(cgb.merit, static_argnums=0)(cfg, params, state, state.gp.x)))
    assert 0.0 < float(info["exploitation"]) < 1.0
    # the paper's literal step (Eq. 2) reaches the same maximum, in more steps
    assert cfg.rule == "newton"
    literal = jax.jit(cgb.maxima, static_argnums=0)(cfg.replace(step="bound"), params, state)
    np.testing.assert_allclose(np.asarray(literal.x)[inner], np.asarray(found.x)[inner], atol=2e-3)
    steps, steps_literal = np.asarray(found.steps)[inner], np.asarray(literal.steps)[inner]
    assert steps.mean() < steps_literal.mean() and int(np.max(found.status)) < cgb.STATUS_MAX_STEPS


def test_superposition_bound_finds_the_maximum():
    """The paper's bound (slow, many steps) reaches the maximum of a 1-D bump with noisy data."""
    x = np.linspace(0.1, 0.9, 5)[:, None]
    y = np.exp(-0.5 * ((x[:, 0] - 0.55) / 0.2) ** 2)
    cfg = cgb.Config(n_dims=1, capacity=5, bound="superposition", max_ascent_steps=2000)
    params = cgb.default_params(cfg, 0.0, 1.0, lengthscale=0.2, noise_var=0.05)
    state = cgb.init(cfg, params, x, y)
    action, info = jax.jit(cgb.ask, static_argnums=1)(None, cfg, params, state)
    grid = np.linspace(0, 1, 20001)[:, None]
    merits = np.asarray(cgb.merit(cfg, params, state, grid))
    assert abs(float(action[0]) - grid[np.argmax(merits), 0]) < 5e-3
    assert float(info["merit"]) >= merits.max() - 2e-4  # still creeping up after 2000 steps


def test_vmap_over_starts_equals_loop(x64):
    """float64: in float32 the batched and the single matmuls round differently and flat maxima amplify it."""
    cfg, params, state = _problem(5)
    found = jax.jit(cgb.maxima, static_argnums=0)(cfg, params, state)
    mdl = cgb.model(cfg, params, state)
    ascend = jax.jit(cgb.ascend, static_argnums=0)
    for j in range(N):
        x, info = ascend(cfg, mdl, state.gp.x[j])
        np.testing.assert_allclose(np.asarray(found.x[j]), np.asarray(x), rtol=0, atol=1e-9)
        assert int(found.steps[j]) == int(info["steps"]) and int(found.status[j]) == int(info["status"])
    # frozen starts: the stopping test every step or every check_every steps gives the same ascent
    assert cfg.check_every > 1
    every = jax.jit(cgb.maxima, static_argnums=0)(cfg.replace(check_every=1), params, state)
    np.testing.assert_allclose(np.asarray(every.x), np.asarray(found.x), rtol=0, atol=1e-9)
    np.testing.assert_array_equal(np.asarray(every.steps), np.asarray(found.steps))
    np.testing.assert_array_equal(np.asarray(every.status), np.asarray(found.status))


def test_jitted_bandit_loop_and_convergence():
    """ask/tell in one lax.scan (no recompiles), float32, on a 1-D reward; exploitation and the criterion rise."""
    cfg = cgb.Config(n_dims=1, capacity=24)
    params = cgb.default_params(cfg, 0.0, 1.0, lengthscale=0.1)
    x0 = np.linspace(0.0, 1.0, 4)[:, None]  # 4 equispaced initial points (paper §4.1)

    def reward(x):
        return jnp.exp(-0.5 * jnp.square((x[0] - 0.7) / 0.1))

    state = cgb.init(cfg, params, x0, jax.vmap(reward)(jnp.asarray(x0, jnp.float32)))

    @jax.jit
    def run(state):
        def trial(state, key):
            action, info = cgb.ask(key, cfg, params, state)
            return cgb.tell(cfg, params, state, action, reward(action)), (action, info)

        return jax.lax.scan(trial, state, jax.random.split(jax.random.key(0), 20))

    final, (actions, info) = run(state)
    assert run._cache_size() == 1
    run(state)
    assert run._cache_size() == 1
    assert int(final.count) == 24
    ex = np.asarray(info["exploitation"])
    assert np.all(np.isfinite(ex)) and ex[:3].mean() < ex[-3:].mean() and ex[-1] > 0.9
    assert bool(info["converged"][-1]) and not bool(info["converged"][0])
    assert abs(float(actions[-1, 0]) - 0.7) < 0.02
    assert int(np.sum(info["nonfinite"])) == 0 and int(np.max(info["hit_max_steps"])) == 0


def test_nonfinite_reward_is_replaced_and_counted():
    cfg, params, state = _problem(1, dtype=jnp.float32, n=8)
    state = cgb.init(cfg, params, np.asarray(state.gp.x[:6]), np.array([0.1, np.nan, 0.3, 0.2, 0.4, 0.5]))
    state = jax.jit(cgb.tell, static_argnums=0)(cfg, params, state, jnp.array([0.5, 0.5]), jnp.array(jnp.inf))
    assert int(state.nonfinite) == 2 and int(state.count) == 7
    assert float(state.gp.y[1]) == 0.0 and float(state.gp.y[6]) == 0.0
    _, info = jax.jit(cgb.ask, static_argnums=1)(None, cfg, params, state)
    assert int(info["nonfinite_rewards"]) == 2 and np.isfinite(float(info["merit"]))


def test_bad_input():
    cfg, params, state = _problem(0, dtype=jnp.float32)
    with pytest.raises(ValueError, match="action"):
        cgb.tell(cfg, params, state, jnp.array([0.5, 1.5]), jnp.array(0.0))
    with pytest.raises(ValueError, match="x_init"):
        cgb.init(cfg, params, np.array([[0.5, -0.1]]), np.array([0.0]))
    with pytest.raises(ValueError, match="together"):
        cgb.init(cfg, params, np.array([[0.5, 0.5]]))
    empty = cgb.init(cfg, params)
    with pytest.raises(ValueError, match="no initial points"):
        cgb.ask(None, cfg, params, empty)
    with pytest.raises(ValueError, match="no initial points"):
        jax.jit(cgb.ask, static_argnums=1)(None, cfg, params, empty)
    one = cgb.tell(cfg, params, empty, jnp.array([0.5, 0.5]), jnp.array(1.0))
    # a state that is not traced (closed over: the count stays concrete) with count 1 passes the
    # check; traced only, so nothing compiles (ask's numerics are the other tests')
    action, _ = jax.eval_shape(lambda: cgb.ask(None, cfg, params, one))
    assert action.shape == (2,)
    with pytest.raises(ValueError, match="reward"):
        cgb.tell(cfg, params, state, jnp.array([0.5, 0.5]), jnp.array([1.0]))
    for bad in (
        dict(capacity=0),
        dict(max_step=0.0),
        dict(bound="exact"),
        dict(radius_ratio=1.0),
        dict(tolerance=-1.0),
        dict(step="line"),
        dict(check_every=0),
        dict(expansions=(0.5,)),
        dict(shifts=(0.0,)),
        dict(newton_expansions=(1.0,)),
    ):
        with pytest.raises(ValueError, match=next(iter(bad))):
            cgb.Config(n_dims=2, **{"capacity": 4} | bad)
    with pytest.raises(ValueError, match="low"):
        cgb.default_params(cfg, 1.0, 0.0)
    with pytest.raises(ValueError, match="unknown"):
        cgb.default_params(cfg, 0.0, 1.0, sigma=1.0)
