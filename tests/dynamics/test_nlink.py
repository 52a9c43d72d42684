import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mpjax._linalg import spd_solve
from mpjax.dynamics import nlink
from mpjax.dynamics.integrators import integrate
from tests.conftest import float64


def random_chain(n=4, friction=0.0):
    rng = np.random.default_rng(n)
    return nlink.make_chain(
        length=rng.uniform(0.3, 1.2, n),
        mass=rng.uniform(1, 30, n),
        com=rng.uniform(0.1, 0.9, n),
        inertia=rng.uniform(0.05, 3, n),
        offset=rng.uniform(-1, 1, n),
        friction=np.full(n, friction),
        dtype=jnp.float64,
    )


def lagrangian_reference(p, q, qd, tau):
    """q̈ and M(q) from automatic differentiation of L = T − V (kinetic energy from the
    Jacobians of the centres of mass), independent of the closed forms."""

    def lagrangian(q, qd):
        jac = jax.jacfwd(lambda q: nlink.com_positions(p, q))(q)  # (n, 2, n)
        v = jac @ qd
        omega = jnp.cumsum(qd)
        kinetic = 0.5 * (p.mass * (v**2).sum(-1)).sum() + 0.5 * (p.inertia * omega**2).sum()
        return kinetic - nlink.potential_energy(p, q)

    mass = jax.hessian(lagrangian, argnums=1)(q, qd)
    dl_dq = jax.grad(lagrangian, 0)(q, qd)
    mixed = jax.jacfwd(jax.grad(lagrangian, 1), 0)(q, qd) @ qd
    return jnp.linalg.solve(mass, tau - p.friction * qd + dl_dq - mixed), mass


@pytest.mark.parametrize("n", [1, 2, 4])
def test_closed_form_equals_autodiff_lagrangian(n):
    with float64():
        p = random_chain(n, friction=0.3)
        kq, kv, kt = jax.random.split(jax.random.PRNGKey(n), 3)
        q, qd = jax.random.normal(kq, (5, n)), jax.random.normal(kv, (5, n))
        tau = 10 * jax.random.normal(kt, (5, n))

        @jax.jit
        @jax.vmap
        def both(q, qd, tau):
            qdd_ref, mass_ref = lagrangian_reference(p, q, qd, tau)
            ours = (nlink.mass_matrix(p, q), nlink.forward_dynamics(p, q, qd, tau), nlink.kinetic_energy(p, q, qd))
            return (mass_ref, qdd_ref, 0.5 * qd @ mass_ref @ qd), ours

        ref, ours = both(q, qd, tau)
        for r, o in zip(ref, ours, strict=True):
            np.testing.assert_allclose(o, r, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("preset, dt", [("two_link_balancer", 0.01), ("four_link_balancer", 0.002)])
def test_energy_conservation_rk4(preset, dt):
    """Frictionless chain swinging freely (hanging, 0.5 rad per joint), RK4, 10 s, float64."""
    with float64():
        p = getattr(nlink, preset)(jnp.float64)
        n = p.n_links
        p = p.replace(offset=p.offset.at[0].add(jnp.pi))  # hang from the pivot
        x0 = jnp.concatenate([jnp.full(n, 0.5), jnp.zeros(n)])
        zero = jnp.zeros(n)

        def body(x, _):
            x = integrate(lambda s, u: nlink.derivative(p, s, u), x, zero, dt, "rk4")
            return x, nlink.energy(p, x)

        _, energies = jax.lax.scan(body, x0, None, length=round(10.0 / dt))
        e0 = nlink.energy(p, x0)
        drift = float(jnp.max(jnp.abs(energies - e0)) / jnp.abs(e0))
    assert drift < 1e-4


def test_friction_dissipates():
    with float64():
        p = random_chain(3, friction=2.0)
        x = jnp.concatenate([jnp.full(3, 0.4), jnp.ones(3)])

        def body(x, _):
            x = integrate(lambda s, u: nlink.derivative(p, s, u), x, jnp.zeros(3), 0.01, "rk4")
            return x, nlink.energy(p, x)

        _, e = jax.lax.scan(body, x, None, length=50)
        e = np.concatenate([[float(nlink.energy(p, x))], np.asarray(e)])
    assert np.all(np.diff(e) <= 1e-9) and e[-1] < e[0]


def test_impulse_changes_momentum_by_jacobian_transpose_force():
    """M(q) Δq̇ = J_p(q)ᵀ F with J_p from autodiff of the point position."""
    with float64():
        p = random_chain(4)
        q = jnp.array([0.2, -0.4, 0.7, 0.1])
        impulse = jnp.array([25.0, -3.0])

        @jax.jit
        def check(q, distance):
            out = []
            for link in range(4):
                dqd = nlink.push_velocity_jump(p, q, link, distance, impulse)
                jac = jax.jacfwd(lambda q: nlink.point_position(p, q, link, distance))(q)
                out.append(
                    (nlink.point_jacobian(p, q, link, distance), jac, nlink.mass_matrix(p, q) @ dqd, jac.T @ impulse)
                )
            return out

        for ours_jac, jac, momentum, expected in check(q, 0.37):
            np.testing.assert_allclose(ours_jac, jac, atol=1e-12)
            np.testing.assert_allclose(momentum, expected, rtol=1e-10, atol=1e-10)


def test_four_link_push_close_to_table_8_6():
    """Shoulder push from behind: Table 8.6 jumps within 15 % (0.1e-2 absolute for the arm)."""
    p = nlink.four_link_balancer(jnp.float32)
    assert float(p.mass.sum()) == pytest.approx(70.0, rel=1e-5)
    assert float(p.length[:3].sum()) == pytest.approx(0.779 * 2.0, rel=1e-4)
    jump = np.asarray(nlink.push_velocity_jump(p, jnp.zeros(4), 2, p.length[2], jnp.array([1.0, 0.0])))
    paper = np.array([1.2e-2, -7.4e-2, 5.1e-2, -0.4e-2])  # ankle, knee, hip, arm
    assert np.all(np.abs(jump - paper) <= np.maximum(0.15 * np.abs(paper), 0.1e-2)), jump
    assert np.all(np.sign(jump) == np.sign(paper))


def test_presets_limits():
    two = nlink.two_link_balancer()
    np.testing.assert_allclose(two.torque_limit, [70, 500])
    np.testing.assert_allclose(two.mass, [35, 35])
    four = nlink.four_link_balancer()
    np.testing.assert_allclose(four.torque_limit, [70, 500, 500, 250])
    np.testing.assert_allclose(four.joint_low, [-0.8, -0.05, -2.0, -0.6])
    np.testing.assert_allclose(four.joint_high, [0.8, 2.5, 0.1, 3.0])
    assert bool(nlink.within_joint_limits(four, jnp.zeros(4)))
    assert not bool(nlink.within_joint_limits(four, jnp.array([0.0, -0.1, 0.0, 0.0])))
    # the arm hangs down at q = 0: the chain's end is below the shoulder
    ends = nlink.joint_positions(four, jnp.zeros(4))
    assert float(ends[4, 1]) < float(ends[3, 1])


def test_spd_solve_matches_numpy():
    rng = np.random.default_rng(0)
    for n in (1, 3, 8, 10):
        a = rng.normal(size=(n, n))
        a = a @ a.T + n * np.eye(n)
        b = rng.normal(size=n)
        np.testing.assert_allclose(spd_solve(jnp.asarray(a), jnp.asarray(b)), np.linalg.solve(a, b), rtol=2e-4)


def test_make_chain_validation():
    with pytest.raises(ValueError, match="mass=.*must have 2 entries"):
        nlink.make_chain([1.0, 1.0], [1.0])
    with pytest.raises(ValueError, match="length=.*must be > 0"):
        nlink.make_chain([1.0, -1.0], [1.0, 1.0])
    with pytest.raises(ValueError, match="joint_low=.*must be < joint_high"):
        nlink.make_chain([1.0], [1.0], joint_low=[0.5], joint_high=[0.1])
    with pytest.raises(ValueError, match="torque_limit"):
        nlink.make_chain([1.0], [1.0], torque_limit=[0.0])
    with pytest.raises(ValueError, match="com=.*must have 1 entries"):
        nlink.make_chain([1.0], [1.0], com=[0.5, 0.5])


def test_float32_and_float64_dtypes():
    for dtype in (jnp.float32,):
        p = nlink.four_link_balancer(dtype)
        x = jnp.zeros(8, dtype)
        assert nlink.derivative(p, x, jnp.zeros(4, dtype)).dtype == dtype
    with float64():
        p = nlink.four_link_balancer(jnp.float64)
        assert nlink.derivative(p, jnp.zeros(8), jnp.zeros(4)).dtype == jnp.float64


def test_default_dtype_follows_x64_and_mixed_dtypes_raise():
    """Defaults are JAX's default float; a chain refuses a state of the other precision."""
    for build in (lambda **kw: nlink.make_chain([1.0, 1.0], [1.0, 2.0], **kw), nlink.two_link_balancer):
        assert build().mass.dtype == jnp.float32
        assert build(dtype=jnp.float32).gravity.dtype == jnp.float32
        with float64():
            assert build().mass.dtype == jnp.float64
            assert build().gravity.dtype == jnp.float64
            assert build(dtype=jnp.float32).mass.dtype == jnp.float32  # explicit dtype wins
    with float64():
        assert nlink.four_link_balancer().length.dtype == jnp.float64
        p32, p64 = nlink.four_link_balancer(jnp.float32), nlink.four_link_balancer()
        x32, x64, tau = jnp.zeros(8, jnp.float32), jnp.zeros(8, jnp.float64), jnp.zeros(4)
        assert nlink.derivative(p64, x64, tau).dtype == jnp.float64
        assert nlink.derivative(p32, x32, tau.astype(jnp.float32)).dtype == jnp.float32
        calls = [
            lambda p, x: nlink.derivative(p, x, tau),
            lambda p, x: nlink.forward_dynamics(p, x[:4], x[4:], tau),
            lambda p, x: nlink.energy(p, x),
            lambda p, x: nlink.mass_matrix(p, x[:4]),
            lambda p, x: nlink.bias_forces(p, x[:4], x[4:]),
            lambda p, x: nlink.joint_positions(p, x[:4]),
            lambda p, x: nlink.push_velocity_jump(p, x[:4], 2, 0.5, jnp.array([1.0, 0.0])),
        ]
        for call in calls:
            with pytest.raises(ValueError, match="chain dtype float32 != state dtype float64"):
                call(p32, x64)
            with pytest.raises(ValueError, match="chain dtype float64 != state dtype float32"):
                jax.jit(call)(p64, x32)  # at trace time
