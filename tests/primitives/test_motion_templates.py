"""Motion templates (thesis Ch. 7 Table 7.1, Ch. 10 appendix); their executor: test_smdp.py."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mpjax import params
from mpjax.primitives import motion_templates as mt

# Ch. 10 velocity-template parameters of the 2-link balancer (also test_smdp.py's balance schedule)
BALANCE_M1 = mt.ApproachParams(
    d1=jnp.float32(0.15),
    d2=jnp.float32(0.2),
    c1=jnp.array([1.0, 0.5]),
    c2=jnp.array([0.8, 1.2]),
    p1=jnp.array([0.2, 0.5]),
    kp=jnp.array([300.0, 800.0]),
    kd=jnp.array([40.0, 80.0]),
)
BALANCE_M2 = mt.StabilizeParams(
    d1=jnp.float32(0.2),
    c1=jnp.array([1.0, 1.0]),
    c2=jnp.array([2.0, 3.0]),
    kp=jnp.array([300.0, 800.0]),
    kd=jnp.array([40.0, 80.0]),
)


# ---------------------------------------------------------------------------------------
# Elementary functions and the Table 7.1 profiles


def test_log_cosh_is_stable(x64):
    x = jnp.array([-1000.0, -30.0, -1.0, -0.999, -0.3, -1e-9, 0.0, 1e-5, 0.5, 1.0, 5.0, 700.0, 1e4])
    got = np.asarray(jax.jit(mt.log_cosh)(x))
    xn = np.asarray(x)
    with np.errstate(over="ignore"):
        ref = np.where(np.abs(xn) < 300, np.log(np.cosh(np.clip(xn, -300, 300))), np.abs(xn) - np.log(2.0))
    small = np.abs(xn) < 1e-3
    ref[small] = xn[small] ** 2 / 2 - xn[small] ** 4 / 12  # log(cosh) loses the relative precision there
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-300)
    grads = jax.jit(jax.vmap(jax.grad(mt.log_cosh)))(x)
    np.testing.assert_allclose(grads, np.tanh(xn), rtol=1e-12, atol=1e-15)
    assert np.isfinite(float(mt.log_cosh(jnp.float32(1e30))))


def test_table_7_1_forms():
    a, o, d = jnp.array([2.0, -1.5]), jnp.array([4.0, 1.0]), jnp.float32(0.5)
    ts = np.linspace(0.0, 0.5, 7)
    for t in ts:
        x = t / 0.5
        # the printed sigmoids, term by term
        m0 = np.asarray(a) * (1 - 2 / (1 + np.exp(np.asarray(o) - np.asarray(o) / 0.5 * t)))
        m1 = np.asarray(a) * (2 / (1 + np.exp(-6 * np.asarray(o) / 0.5 * t)) - 1)
        m1_offset = np.asarray(a) * (2 / (1 + np.exp(np.asarray(o) - 6 * x)) - 1)
        np.testing.assert_allclose(mt.first_torque(a, o, d, t), m0, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(mt.rise_torque(a, o, d, t), m1, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(mt.rise_torque(a, o, d, t, "offset"), m1_offset, rtol=1e-5, atol=1e-6)
    # stated values at t = 0 and t = d
    np.testing.assert_allclose(mt.first_torque(a, o, d, 0.0), a * np.tanh(o / 2), rtol=1e-6)
    np.testing.assert_allclose(mt.first_torque(a, o, d, 0.5), 0.0, atol=1e-7)
    np.testing.assert_allclose(mt.rise_torque(a, o, d, 0.0), 0.0, atol=1e-7)
    np.testing.assert_allclose(mt.rise_torque(a, o, d, 0.5), a * np.tanh(3 * o), rtol=1e-6)
    np.testing.assert_allclose(mt.rise_torque(a, o, d, 0.0, "offset"), -a * np.tanh(o / 2), rtol=1e-6)
    u_t = jnp.array([3.0, -2.0])
    np.testing.assert_allclose(mt.fall_torque(u_t, o, d, 0.0), u_t, rtol=1e-6)  # starts at u_t
    np.testing.assert_allclose(mt.fall_torque(u_t, o, d, 0.5), 0.0, atol=1e-7)
    np.testing.assert_allclose(mt.fall_torque(u_t, o, d, 0.0, "literal"), u_t * np.tanh(o / 2), rtol=1e-6)
    # o → 0: the normalised fall tends to the linear ramp u_t (1 − t/d), continuously
    for o_small in (0.0, 1e-6, 1.9e-3, 2.1e-3):
        got = mt.fall_torque(u_t, jnp.full((2,), o_small), d, 0.2)
        np.testing.assert_allclose(got, u_t * 0.6, rtol=1e-5)
    # sign symmetry m3 = −m1 and m4 = m2's formula (the sign is carried by u_t)
    lib = mt.torque_templates(mt.TorqueTemplateConfig(n_joints=2))
    w_rise = jnp.concatenate([a, o, jnp.array([0.5])])
    obs = jnp.zeros((4,))
    for t in (0.0, 0.1, 0.45):
        m1 = lib.templates[mt.M1].action(w_rise, t, obs, obs, u_t)
        m3 = lib.templates[mt.M3].action(w_rise, t, obs, obs, u_t)
        np.testing.assert_allclose(m3, -m1, rtol=1e-7)
        w_fall = jnp.concatenate([o, jnp.array([0.5])])
        m2 = lib.templates[mt.M2].action(w_fall, t, obs, obs, u_t)
        np.testing.assert_allclose(lib.templates[mt.M4].action(w_fall, t, obs, obs, -u_t), -m2, rtol=1e-7)
    # m5: −K1 q − K2 q̇ from the observation [q, q̇]
    k = jnp.arange(8.0)
    q, qd = jnp.array([0.1, -0.2]), jnp.array([0.3, 0.4])
    ref = -k[:4].reshape(2, 2) @ q - k[4:].reshape(2, 2) @ qd
    np.testing.assert_allclose(lib.templates[mt.M5].action(k, 0.0, jnp.concatenate([q, qd]), obs, u_t), ref, rtol=1e-6)


def test_parameter_counts_and_vectors():
    counts = {
        (mt.torque_templates(), "torque 1-link"): (3, 3, 2, 3, 2, 2),
        (mt.torque_templates(mt.TorqueTemplateConfig(n_joints=2)), "torque 2-link"): (5, 5, 3, 5, 3, 8),
        (mt.velocity_templates(), "velocity 2-link"): (12, 9),  # Ch. 10 appendix
        (mt.velocity_templates(mt.VelocityTemplateConfig(n_joints=4)), "velocity 4-link"): (22, 17),
    }
    templates = []
    for (lib, label), expected in counts.items():
        assert lib.param_sizes == expected, label
        assert lib.n_params == max(expected)
        templates += lib.templates
        for tpl in lib.templates:
            with pytest.raises(ValueError, match=rf"shape \({tpl.n_params},\)"):
                tpl.from_vector(np.zeros(tpl.n_params + 1))
    # to_vector inverts from_vector, every template in one compiled call
    ws = [jnp.arange(1.0, tpl.n_params + 1) for tpl in templates]
    back = jax.jit(lambda ws: [mt.to_vector(mt.from_vector(t, w)) for t, w in zip(templates, ws, strict=True)])(ws)
    for w, v in zip(ws, back, strict=True):
        np.testing.assert_array_equal(v, w)
    p = mt.velocity_templates().templates[0].from_vector(jnp.arange(12.0))
    assert float(p.d1) == 0.0 and float(p.d2) == 1.0
    np.testing.assert_array_equal(p.c1, [2, 3])
    np.testing.assert_array_equal(p.kd, [10, 11])
    # w is the Params raveled by mpjax.params (field order, row-major): [K1, K2, p, d] for the set-point m1
    tpl = mt.push_recovery_templates().templates[1]
    lay = tpl.layout(jnp.float32)
    assert lay is tpl.layout(np.float32) and lay.paths == (".k1", ".k2", ".p", ".d") and lay.size == tpl.n_params
    p = tpl.from_vector(jnp.arange(11.0))
    np.testing.assert_array_equal(p.k1, [[0, 1], [2, 3]])
    np.testing.assert_array_equal(p.k2, [[4, 5], [6, 7]])
    np.testing.assert_array_equal(p.p, [8, 9])
    assert p.d.shape == () and float(p.d) == 10.0 and float(tpl.duration(jnp.arange(11.0))) == 10.0
    np.testing.assert_array_equal(params.ravel(p), jnp.arange(11.0))
    with pytest.raises(ValueError, match="not motion-template parameters"):
        mt.to_vector({"k1": jnp.zeros((2, 2))})


def test_allowed_set_rule():
    lib = mt.torque_templates()
    table = np.stack([np.asarray(lib.allowed_mask(prev)) for prev in range(-1, 6)])
    expected = {-1: [0], 0: [3, 5], 3: [4], 4: [1, 5], 1: [2], 2: [3, 5], 5: []}
    for prev, nxt in expected.items():
        np.testing.assert_array_equal(np.flatnonzero(table[prev + 1]), nxt, err_msg=f"after {prev}")
    mid = mt.torque_templates(mt.TorqueTemplateConfig(balance_mid_peak=True))
    np.testing.assert_array_equal(np.flatnonzero(mid.allowed_mask(mt.M3)), [mt.M4, mt.M5])
    np.testing.assert_array_equal(np.flatnonzero(mid.allowed_mask(mt.M1)), [mt.M2, mt.M5])
    jitted = jax.jit(lambda prev: mt.allowed_mask(lib, prev))
    np.testing.assert_array_equal(jax.vmap(jitted)(jnp.arange(-1, 6)), table)
    assert not np.any(jitted(7)) and not np.any(jitted(-3))
    vel = mt.velocity_templates()
    np.testing.assert_array_equal(np.stack([vel.allowed_mask(p) for p in (-1, 0, 1)]), [[1, 0], [0, 1], [0, 0]])


# ---------------------------------------------------------------------------------------
# Ch. 10 velocity profiles


def _cumulative_trapezoid(v, dt):
    return np.concatenate([np.zeros((1, v.shape[1])), np.cumsum(0.5 * (v[1:] + v[:-1]) * dt, axis=0)])


def _profile_at(profile, points, end, dt=1e-5):
    """Evaluate ``profile`` (t -> (q_D, v_D)) at ``points`` and on a fine grid over [0, end], in one call."""
    grid = np.arange(0, round(end / dt) + 1) * dt
    q, v = jax.jit(jax.vmap(profile))(jnp.concatenate([jnp.asarray(points), jnp.asarray(grid)]))
    k = len(points)
    return np.asarray(q[:k]), np.asarray(v[:k]), np.asarray(q[k:]), np.asarray(v[k:]), dt


def test_velocity_m1_closed_form(x64):
    p = mt.ApproachParams(
        d1=jnp.float64(0.3),
        d2=jnp.float64(0.45),
        c1=jnp.array([1.0, 0.4]),
        c2=jnp.array([0.7, 1.5]),
        p1=jnp.array([0.35, -0.2]),
        kp=jnp.ones(2),
        kd=jnp.ones(2),
    )
    q0, v0 = np.array([0.05, 0.1]), np.array([0.8, -1.2])
    end = 0.75
    ts = np.array([0.0, 0.1, 0.29, 0.31, 0.6, 0.74])
    points = np.concatenate([[0.0, end, end + 0.5, 0.3 - 1e-9, 0.3 + 1e-9], ts])
    q, v, q_grid, v_grid, dt = _profile_at(lambda t: mt.approach_profile(p, q0, v0, t), points, end)
    np.testing.assert_allclose(q[0], q0, atol=1e-14)
    np.testing.assert_allclose(v[0], v0, atol=1e-14)
    np.testing.assert_allclose(q[1], p.p1, atol=1e-12)  # q_D(d1 + d2) = p1 (absolute set-point)
    np.testing.assert_allclose(v[1], 0.0, atol=1e-12)  # v_D(d1 + d2) = 0
    np.testing.assert_allclose(q[2], p.p1, atol=1e-12)  # held afterwards
    np.testing.assert_allclose(v[3], v[4], atol=1e-7)  # velocity (and position) continuous at d1
    np.testing.assert_allclose(q[3], q[4], atol=1e-9)
    # the constants k1, k̃1 of spec part 4 §4
    k1, kt1 = (np.asarray(k) for k in mt.approach_constants(p, q0, v0))
    c1, c2, d1, d2 = np.asarray(p.c1), np.asarray(p.c2), 0.3, 0.45
    t1, t2 = np.tanh(3 * c1), np.tanh(3 * c2)
    a_ = d1 / (3 * c1) * np.log(np.cosh(3 * c1))
    b_ = d2 / (3 * c2) * np.log(np.cosh(3 * c2))
    k1_ref = (np.asarray(p.p1) - q0 - v0 * d1 - v0 * b_ / t2) / (a_ + t1 * b_ / t2)
    np.testing.assert_allclose(k1, k1_ref, rtol=1e-12)
    np.testing.assert_allclose(kt1, -(v0 + k1_ref * t1) / t2, rtol=1e-12)
    # the printed profiles with these constants
    tt = ts[:, None]
    printed = np.where(
        tt < d1,
        -k1 * (1 - 2 / (1 + np.exp(-6 / d1 * c1 * tt))) + v0,
        kt1 * (1 - 2 / (1 + np.exp(-6 * c2 * (1 - (tt - d1) / d2)))),
    )
    np.testing.assert_allclose(v[5:], printed, rtol=1e-10, atol=1e-12)
    # closed-form q_D against numerical integration of v_D
    np.testing.assert_allclose(q_grid, q0 + _cumulative_trapezoid(v_grid, dt), atol=1e-6)
    # slopes near 0 (series branch) continue the direct branch; c = 0 is the linear limit
    profile = jax.jit(mt.approach_profile)
    near = [profile(p.replace(c1=jnp.full(2, c), c2=jnp.full(2, c)), q0, v0, 0.5) for c in (3.3e-4, 3.4e-4)]
    np.testing.assert_allclose(near[0][0], near[1][0], atol=1e-7)
    zero = profile(p.replace(c1=jnp.zeros(2), c2=jnp.zeros(2)), q0, v0, end)
    np.testing.assert_allclose(zero[0], p.p1, atol=1e-12)


def test_velocity_m2_closed_form(x64):
    p = mt.StabilizeParams(
        d1=jnp.float64(0.25), c1=jnp.array([0.9, 1.4]), c2=jnp.array([2.0, 0.8]), kp=jnp.ones(2), kd=jnp.ones(2)
    )
    q0, v0, target = np.array([0.3, 0.9]), np.array([-0.5, 1.0]), np.array([0.0, np.pi])
    points = [0.0, 0.25 - 1e-9, 0.25 + 1e-9, 80.0]
    q, v, q_grid, v_grid, dt = _profile_at(lambda t: mt.stabilize_profile(p, q0, v0, target, t), points, 1.5)
    np.testing.assert_allclose(q[0], q0, atol=1e-14)
    np.testing.assert_allclose(v[0], v0, atol=1e-14)
    np.testing.assert_allclose(v[1], v[2], atol=1e-7)  # continuous at d1
    np.testing.assert_allclose(q[1], q[2], atol=1e-9)
    np.testing.assert_allclose(q[3], target, atol=1e-12)  # q_D → q* as t → ∞
    np.testing.assert_allclose(v[3], 0.0, atol=1e-12)
    k2, kt2 = (np.asarray(k) for k in mt.stabilize_constants(p, q0, v0, target))
    c1, c2, d1 = np.asarray(p.c1), np.asarray(p.c2), 0.25
    t1 = np.tanh(3 * c1)
    a_ = d1 / (3 * c1) * np.log(np.cosh(3 * c1))
    k2_ref = (target - q0 - v0 * d1 - v0 / c2) / (a_ + t1 / c2)  # spec part 4 §4.3
    np.testing.assert_allclose(k2, k2_ref, rtol=1e-12)
    np.testing.assert_allclose(kt2, v0 + k2_ref * t1, rtol=1e-12)
    np.testing.assert_allclose(q_grid, q0 + _cumulative_trapezoid(v_grid, dt), atol=1e-6)
    # no decay (c2 = 0) stays finite
    q_c0, v_c0 = mt.stabilize_profile(p.replace(c2=jnp.zeros(2)), q0, v0, target, 3.0)
    assert np.all(np.isfinite(q_c0)) and np.all(np.isfinite(v_c0))


def test_tracking_controller():
    tpl = mt.velocity_templates().templates[0]
    w = mt.to_vector(BALANCE_M1)
    start_obs = jnp.array([0.01, -0.02, 0.4, 0.7, 25.0])
    obs = jnp.array([0.05, 0.03, 0.1, 0.2, 25.0])
    q_d, v_d = mt.approach_profile(BALANCE_M1, start_obs[:2], start_obs[2:4], 0.1)
    ref = BALANCE_M1.kp * (q_d - obs[:2]) + BALANCE_M1.kd * (v_d - obs[2:4])
    np.testing.assert_allclose(tpl.action(w, 0.1, obs, start_obs, jnp.zeros(2)), ref, rtol=1e-6)
    stab = mt.velocity_templates(mt.VelocityTemplateConfig(target=(0.0, 0.5))).templates[1]
    q_d, v_d = mt.stabilize_profile(BALANCE_M2, start_obs[:2], start_obs[2:4], jnp.array([0.0, 0.5]), 0.3)
    ref = BALANCE_M2.kp * (q_d - obs[:2]) + BALANCE_M2.kd * (v_d - obs[2:4])
    np.testing.assert_allclose(stab.action(mt.to_vector(BALANCE_M2), 0.3, obs, start_obs, jnp.zeros(2)), ref, rtol=1e-6)


def test_value_errors():
    lib = mt.torque_templates()
    with pytest.raises(ValueError, match="rise_form='cubic'"):
        mt.torque_templates(mt.TorqueTemplateConfig(rise_form="cubic"))
    with pytest.raises(ValueError, match="fall_height='max'"):
        mt.torque_templates(mt.TorqueTemplateConfig(fall_height="max"))
    with pytest.raises(ValueError, match="allowed must be 3 rows"):
        mt.TemplateLibrary(templates=lib.templates[:2], allowed=((True, False),))
    with pytest.raises(ValueError, match="target=.* must have n_joints=2"):
        mt.velocity_templates(mt.VelocityTemplateConfig(target=(0.0,)))
    with pytest.raises(ValueError, match="name='m9'"):
        lib.index("m9")


def test_push_recovery_templates():
    """Ch. 7 §7.8.3: m0 (8 gains, holds upright) directly, or m1 (11 parameters) then m0
    (its episode: test_smdp.py)."""
    lib = mt.push_recovery_templates()
    assert lib.names == ("m0", "m1") and lib.param_sizes == (8, 11)
    np.testing.assert_array_equal(lib.allowed_mask(mt.START), [True, True])
    np.testing.assert_array_equal(lib.allowed_mask(1), [True, False])
    np.testing.assert_array_equal(lib.allowed_mask(0), [False, False])
    k1, k2 = jnp.array([[300.0, 0.0], [0.0, 800.0]]), jnp.array([[40.0, 0.0], [0.0, 80.0]])
    m1 = mt.SetPointParams(k1=k1, k2=k2, p=jnp.array([0.1, 0.6]), d=jnp.float32(0.25))
    w = m1.to_vector()
    np.testing.assert_allclose(lib.templates[1].from_vector(w).p, m1.p)
    obs = jnp.array([0.05, 0.2, 0.3, -0.1, 25.0])
    np.testing.assert_allclose(
        lib.templates[1].action(w, 0.0, obs, obs, jnp.zeros(2)),
        k1 @ (m1.p - obs[:2]) - k2 @ obs[2:4],
        rtol=1e-6,
    )
