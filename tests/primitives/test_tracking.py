import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import lsq_linear

from mpjax.dynamics import nlink
from mpjax.primitives import tracking


def random_states(p, batch, seed, acc_scale=30.0):
    """q uniform in the joint ranges, q̇ ~ N(0, 2²), q̈_des ~ N(0, acc_scale²): limits bind."""
    rng = np.random.default_rng(seed)
    n = p.n_links
    q = rng.uniform(np.asarray(p.joint_low), np.asarray(p.joint_high), (batch, n))
    qd = 2.0 * rng.normal(size=(batch, n))
    qdd = acc_scale * rng.normal(size=(batch, n))
    dtype = p.mass.dtype
    return jnp.asarray(q, dtype), jnp.asarray(qd, dtype), jnp.asarray(qdd, dtype)


def friction_chain():
    rng = np.random.default_rng(3)
    return nlink.make_chain(
        length=rng.uniform(0.3, 1.2, 3),
        mass=rng.uniform(1, 30, 3),
        com=rng.uniform(0.1, 0.9, 3),
        inertia=rng.uniform(0.05, 3, 3),
        offset=rng.uniform(-1, 1, 3),
        friction=[0.3, 0.5, 0.1],
        joint_low=[-1.0, -1.0, -1.0],
        joint_high=[1.0, 1.0, 1.0],
        dtype=jnp.float64,
    )


def test_pd_control_diagonal_full_and_clipped():
    q, qd, y, yd = (jnp.asarray(v, jnp.float32) for v in ([0.1, -0.2], [0.0, 1.0], [0.5, 0.3], [0.2, -0.5]))
    kp, kv = jnp.array([100.0, 40.0]), jnp.array([10.0, 4.0])
    u = tracking.pd_control(q, qd, y, yd, kp, kv)
    np.testing.assert_allclose(u, [100 * 0.4 + 10 * 0.2, 40 * 0.5 + 4 * -1.5], rtol=1e-6)
    np.testing.assert_allclose(tracking.pd_control(q, qd, y, yd, jnp.diag(kp), jnp.diag(kv)), u, rtol=1e-6)
    full = jnp.array([[100.0, 5.0], [5.0, 40.0]])
    np.testing.assert_allclose(tracking.pd_control(q, qd, y, yd, full, kv), full @ (y - q) + kv * (yd - qd), rtol=1e-6)
    np.testing.assert_allclose(
        tracking.pd_control(q, qd, y, yd, kp, kv, torque_limit=jnp.array([30.0, 5.0])), [30.0, 5.0]
    )
    np.testing.assert_allclose(tracking.pd_control(q, qd, y, yd, 2.0, 1.0, torque_limit=0.5), [0.5, -0.5])


def test_bias_forces_are_exact_and_inverse_dynamics_round_trips(x64):
    for p in (friction_chain(), nlink.four_link_balancer(jnp.float64)):
        q, qd, qdd = random_states(p, 6, seed=p.n_links)
        u = jnp.asarray(np.random.default_rng(1).normal(size=(6, p.n_links)) * 50)

        @jax.jit
        @jax.vmap
        def check(q, qd, qdd, u):
            mass = nlink.mass_matrix(p, q)
            bias = tracking.bias_forces(p, q, qd)
            free = -mass @ nlink.forward_dynamics(p, q, qd, jnp.zeros_like(q))
            return (
                bias - free,  # n = −M q̈(τ = 0)
                nlink.forward_dynamics(p, q, qd, tracking.inverse_dynamics(p, q, qd, qdd)) - qdd,
                mass @ nlink.forward_dynamics(p, q, qd, u) + bias - u,  # M q̈ + n = u
            )

        for err in check(q, qd, qdd, u):
            np.testing.assert_allclose(err, 0.0, atol=1e-9)


def test_inverse_dynamics_control_tracks_z_without_feedforward_by_default(x64):
    p = nlink.four_link_balancer(jnp.float64)
    q, qd, ydd = random_states(p, 1, seed=0)
    q, qd, ydd = q[0], qd[0], ydd[0]
    y, yd = q + 0.1, qd - 0.2
    kp, kv = jnp.array([50.0, 40.0, 30.0, 20.0]), jnp.array([5.0, 4.0, 3.0, 2.0])
    z = tracking.desired_acceleration(q, qd, y, yd, kp, kv)
    np.testing.assert_allclose(z, kp * 0.1 - kv * 0.2)
    np.testing.assert_allclose(tracking.desired_acceleration(q, qd, y, yd, kp, kv, ydd), z + ydd)
    u = tracking.inverse_dynamics_control(p, q, qd, y, yd, kp, kv)
    np.testing.assert_allclose(nlink.forward_dynamics(p, q, qd, u), z, atol=1e-9)
    u_ff = tracking.inverse_dynamics_control(p, q, qd, y, yd, kp, kv, ydd)
    np.testing.assert_allclose(u_ff - u, nlink.mass_matrix(p, q) @ ydd, atol=1e-8)


def test_constrained_id_respects_limits_beats_clipping_and_reaches_the_optimum(x64):
    """Against scipy's bounded least squares on the 4-link balancer, float64.

    min_u ‖M⁻¹u − (q̈_des + M⁻¹n)‖² over the torque box. BVLS needs max_iter > n here
    (its default, n, stops early on these ill-conditioned problems).

    Measured after 25 iterations on these six states: "newton" matches the optimum to
    ~1e-13 in the objective (relative) and ~1e-12 N·m in u; "gradient" (the thesis'
    scheme) leaves 0.4 %–78 % of the gap between clipping and the optimum (the module
    docstring has a 1000-state study).
    """
    p = nlink.four_link_balancer(jnp.float64)
    lim = np.asarray(p.torque_limit)
    q, qd, qdd = random_states(p, 6, seed=11)
    configs = [
        tracking.ConstrainedIDConfig(0),
        tracking.ConstrainedIDConfig(25),
        tracking.ConstrainedIDConfig(25, "newton"),
    ]

    @jax.jit
    @jax.vmap
    def solve(q, qd, qdd):
        us = [tracking.constrained_inverse_dynamics(p, q, qd, qdd, c) for c in configs]
        return jnp.stack(us), jnp.stack([tracking.acceleration_error(p, q, qd, u, qdd) for u in us])

    us, objective = (np.asarray(a) for a in solve(q, qd, qdd))
    assert np.all(np.abs(us) <= lim)
    clipped, gradient, newton = objective.T
    assert np.all(gradient <= clipped) and np.all(newton <= gradient + 1e-12)

    for b in range(6):
        mass = np.asarray(nlink.mass_matrix(p, q[b]))
        m_inv = np.linalg.inv(mass)
        bias = np.asarray(tracking.bias_forces(p, q[b], qd[b]))
        target = np.asarray(qdd[b]) + m_inv @ bias
        ref = lsq_linear(m_inv, target, bounds=(-lim, lim), method="bvls", tol=1e-14, max_iter=1000)
        optimum = 0.5 * np.sum((m_inv @ ref.x - target) ** 2)
        assert clipped[b] > optimum * (1 + 1e-6)  # the limits bind: clipping is not optimal
        assert newton[b] - optimum <= 1e-9 * max(optimum, 1.0)
        np.testing.assert_allclose(us[b, 2], ref.x, atol=1e-9 * lim.max())
        # The thesis' projected gradient: strictly better than clipping, not at the optimum.
        assert optimum < gradient[b] < clipped[b]


def test_constrained_id_with_slack_limits_is_unconstrained_id(x64):
    p = friction_chain()  # no torque limits (inf)
    q, qd, qdd = random_states(p, 4, seed=2)
    configs = [tracking.ConstrainedIDConfig(25), tracking.ConstrainedIDConfig(25, "newton")]

    @jax.jit
    @jax.vmap
    def solve(q, qd, qdd):
        ref = tracking.inverse_dynamics(p, q, qd, qdd)
        inf = [tracking.constrained_inverse_dynamics(p, q, qd, qdd, c) for c in configs]
        big = [tracking.constrained_inverse_dynamics(p, q, qd, qdd, c, torque_limit=1e6) for c in configs]
        return ref, jnp.stack(inf + big)

    ref, ours = solve(q, qd, qdd)
    np.testing.assert_allclose(ours, jnp.broadcast_to(ref[:, None, :], ours.shape), rtol=1e-9, atol=1e-9)


def test_constrained_id_control_float32_jit_vmap_no_recompile():
    p = nlink.four_link_balancer()
    lim = np.asarray(p.torque_limit)
    q, qd, y = random_states(p, 16, seed=5, acc_scale=0.5)
    kp, kv = jnp.full((4,), 100.0), jnp.full((4,), 20.0)
    config = tracking.ConstrainedIDConfig(25, "newton")

    @jax.jit
    def control(q, qd, y, kp, kv):
        ctrl = lambda q, qd, y: tracking.constrained_inverse_dynamics_control(  # noqa: E731
            p, q, qd, y, jnp.zeros_like(y), kp, kv, config
        )
        return jax.vmap(ctrl)(q, qd, y)

    u = control(q, qd, y, kp, kv)
    assert u.shape == (16, 4) and u.dtype == jnp.float32
    assert np.all(np.isfinite(u)) and np.all(np.abs(np.asarray(u)) <= lim)
    assert np.any(np.isclose(np.abs(np.asarray(u)), lim))  # some limit binds
    control(q + 0.01, qd, y, kp * 2.0, kv)
    assert control._cache_size() == 1


def test_bad_input_raises_naming_the_argument():
    p = nlink.two_link_balancer()
    z = jnp.zeros(2)
    with pytest.raises(ValueError, match="n_iterations"):
        tracking.ConstrainedIDConfig(n_iterations=-1)
    with pytest.raises(ValueError, match="method"):
        tracking.ConstrainedIDConfig(method="adam")
    with pytest.raises(ValueError, match="k_pos"):
        tracking.pd_control(z, z, z, z, jnp.ones(3), jnp.ones(2))
    with pytest.raises(ValueError, match="k_vel"):
        tracking.desired_acceleration(z, z, z, z, jnp.ones(2), jnp.ones((2, 3)))
    with pytest.raises(ValueError, match="yd"):
        tracking.pd_control(z, z, z, jnp.zeros(3), 1.0, 1.0)
    with pytest.raises(ValueError, match="torque_limit"):
        tracking.pd_control(z, z, z, z, 1.0, 1.0, torque_limit=jnp.ones(3))
    with pytest.raises(ValueError, match="qdd_des"):
        tracking.constrained_inverse_dynamics(p, z, z, jnp.zeros(4))
    with pytest.raises(ValueError, match="q has shape"):
        tracking.bias_forces(p, jnp.zeros(3), jnp.zeros(3))
    with pytest.raises(ValueError, match="config"):
        tracking.constrained_inverse_dynamics(p, z, z, z, config=25)
