import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.interpolate import CubicSpline as ScipySpline

from mpjax.primitives import splines


@jax.jit
def fit_evaluate(knots, values, t, velocities=None):
    """One compiled call per shape: fit (clamped iff velocities are given), then evaluate at t."""
    if velocities is None:
        spline = splines.fit_spline(knots, values)
    else:
        spline = splines.fit_spline(knots, values, "clamped", *velocities)
    return splines.evaluate(spline, t)


def random_spline_data(m, d=3, seed=0):
    rng = np.random.default_rng(seed)
    knots = np.cumsum(rng.uniform(0.05, 0.6, m)) - 0.1
    values = rng.normal(size=(m, d))
    return knots, values


@pytest.mark.parametrize("m", [2, 3, 7])
@pytest.mark.parametrize("boundary", ["natural", "clamped"])
def test_matches_scipy_cubic_spline(x64, m, boundary):
    knots, values = random_spline_data(m, seed=m)
    velocities, bc = None, "natural"
    if boundary == "clamped":
        velocities = (np.array([0.3, -1.0, 2.0]), np.array([-0.5, 0.0, 1.5]))
        bc = ((1, velocities[0]), (1, velocities[1]))
    ref = ScipySpline(knots, values, bc_type=bc)
    # Knots, interior points and a little extrapolation on both sides.
    t = np.concatenate([knots, np.linspace(knots[0] - 0.2, knots[-1] + 0.2, 101)])
    for order, got in enumerate(fit_evaluate(knots, values, t, velocities)):
        assert got.shape == (t.shape[0], 3)
        np.testing.assert_allclose(got, ref(t, order), rtol=1e-10, atol=1e-10)


def test_clamped_default_is_at_rest_and_matches_scipy_clamped(x64):
    knots, values = random_spline_data(5)
    t = np.linspace(knots[0], knots[-1], 57)
    ref = ScipySpline(knots, values, bc_type="clamped")
    ours = jax.jit(lambda k, v, t: splines.evaluate(splines.fit_spline(k, v, "clamped"), t))(knots, values, t)
    for order, got in enumerate(ours):
        np.testing.assert_allclose(got, ref(t, order), rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("boundary", ["natural", "clamped"])
def test_interpolates_and_is_c2_at_the_knots(x64, boundary):
    knots, values = random_spline_data(6, seed=3)
    velocities = (np.ones(3), -np.ones(3)) if boundary == "clamped" else None
    eps = 1e-9
    inner = knots[1:-1]
    t = np.concatenate([knots, inner - eps, inner + eps])
    out = fit_evaluate(knots, values, t, velocities)
    pos, vel, acc = (x[:6] for x in out)
    left, right = [x[6:10] for x in out], [x[10:] for x in out]
    np.testing.assert_allclose(pos, values, atol=1e-12)
    if boundary == "natural":
        np.testing.assert_allclose(acc[jnp.array([0, -1])], 0.0, atol=1e-10)
    else:
        np.testing.assert_allclose(vel[0], np.ones(3), atol=1e-10)
        np.testing.assert_allclose(vel[-1], -np.ones(3), atol=1e-10)
    # Left and right limits at every interior knot: the pieces meet in s, s' and s''.
    for a, b in zip(left, right, strict=True):
        np.testing.assert_allclose(a, b, atol=1e-6)


def test_gradient_wrt_via_points_and_knots_matches_finite_differences(x64):
    knots, values = random_spline_data(6, d=2, seed=5)
    start, goal = values[0], values[-1]
    theta = splines.parameters_from_values(values, fix_goal=True)
    t = jnp.linspace(knots[0], knots[-1], 23)
    weights = jnp.linspace(0.5, 2.0, 23)[:, None] * jnp.ones((1, 2))

    def loss(theta, knots):
        s = splines.spline_from_parameters(theta, knots, start, goal, "clamped")
        pos, vel, acc = splines.evaluate(s, t)
        return jnp.sum(weights * jnp.sin(pos)) + 0.1 * jnp.sum(vel**2) + 0.01 * jnp.sum(acc**2)

    g_theta, g_knots = jax.jit(jax.grad(loss, argnums=(0, 1)))(jnp.asarray(theta), jnp.asarray(knots))
    loss = jax.jit(loss)

    def central(f, x, h):
        out = np.zeros_like(x)
        for i in range(x.size):
            e = np.zeros_like(x)
            e[i] = h
            out[i] = (f(x + e) - f(x - e)) / (2 * h)
        return out

    fd_theta = central(lambda th: float(loss(jnp.asarray(th), jnp.asarray(knots))), np.asarray(theta), 1e-6)
    # Interior knots only move the pieces; the ends stay inside [t_0, t_{m−1}] for the FD steps.
    fd_knots = central(lambda kn: float(loss(jnp.asarray(theta), jnp.asarray(kn))), np.asarray(knots), 1e-7)
    np.testing.assert_allclose(g_theta, fd_theta, rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(g_knots[1:-1], fd_knots[1:-1], rtol=1e-5, atol=1e-6)


def test_parameters_round_trip_and_sizes():
    knots, values = random_spline_data(5, d=2)
    assert splines.n_parameters(5, 2) == 8
    assert splines.n_parameters(5, 2, fix_goal=True) == 6
    for fix_goal in (False, True):
        theta = splines.parameters_from_values(values, fix_goal=fix_goal)
        goal = values[-1] if fix_goal else None
        s = splines.spline_from_parameters(theta, knots, values[0], goal)
        np.testing.assert_allclose(s.values, values, rtol=1e-6)


def test_jit_vmap_over_parameters_equals_single_calls_float32():
    knots, values = random_spline_data(5, d=2, seed=7)
    knots = jnp.asarray(knots, jnp.float32)
    start = jnp.asarray(values[0], jnp.float32)
    thetas = jax.random.normal(jax.random.PRNGKey(0), (8, splines.n_parameters(5, 2)))
    t = jnp.linspace(knots[0], knots[-1], 31)

    def rollout(theta):
        return splines.evaluate(splines.spline_from_parameters(theta, knots, start), t)

    batched = jax.jit(jax.vmap(rollout))
    out = batched(thetas)
    assert [o.shape for o in out] == [(8, 31, 2)] * 3
    assert all(o.dtype == jnp.float32 for o in out)
    single = jax.jit(rollout)
    for b in (0, 5):
        for got, want in zip(out, single(thetas[b]), strict=True):
            np.testing.assert_allclose(got[b], want, rtol=1e-5, atol=1e-5)
    batched(thetas + 1.0)
    assert batched._cache_size() == 1
    # Traced knot times (vmapped) are accepted too: only their values cannot be checked.
    per_knots = jax.jit(jax.vmap(lambda k: splines.evaluate(splines.fit_spline(k, values.astype(np.float32)), 0.3)[0]))
    assert per_knots(jnp.stack([knots, knots * 1.1])).shape == (2, 2)


def test_bad_input_raises_naming_the_argument():
    knots, values = random_spline_data(4)
    with pytest.raises(ValueError, match="knots"):
        splines.fit_spline(knots[::-1], values)
    with pytest.raises(ValueError, match="knots"):
        splines.fit_spline(np.array([0.0, 1.0, 1.0, 2.0]), values)
    with pytest.raises(ValueError, match="m ≥ 2"):
        splines.fit_spline(knots[:1], values[:1])
    with pytest.raises(ValueError, match="values"):
        splines.fit_spline(knots, values[:3])
    with pytest.raises(ValueError, match="values"):
        splines.fit_spline(knots, values[:, 0])
    with pytest.raises(ValueError, match="boundary"):
        splines.fit_spline(knots, values, "periodic")
    with pytest.raises(ValueError, match="start_velocity"):
        splines.fit_spline(knots, values, "natural", start_velocity=np.zeros(3))
    with pytest.raises(ValueError, match="end_velocity"):
        splines.fit_spline(knots, values, "clamped", end_velocity=np.zeros(2))
    with pytest.raises(ValueError, match="theta"):
        splines.spline_from_parameters(np.zeros(8), knots, values[0])
    with pytest.raises(ValueError, match="goal"):
        splines.spline_from_parameters(np.zeros(6), knots, values[0], goal=np.zeros(2))
    with pytest.raises(ValueError, match="n_knots"):
        splines.n_parameters(2, 3, fix_goal=True)
