"""DMPs: goal attraction, solver agreement, imitation, gradients, batching, peers, bad input."""

from __future__ import annotations

import contextlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mpjax.primitives import dmp
from tasks import dmp_presets
from tests.conftest import float64

D, K = 3, 10
Y0 = np.array([0.0, 1.0, 2.0])
GOAL = np.array([1.0, -1.0, 0.5])


def _params(config, seed=0, scale=50.0, dtype=np.float32, yd0=(0.2, 0.0, -0.1)):
    w = np.random.default_rng(seed).normal(size=(config.n_dims, config.n_basis)) * scale
    return dmp.make_params(
        config, w.astype(dtype), Y0.astype(dtype), GOAL.astype(dtype), tau=1.0, amplitude=[1.0, 2.0, 0.5], yd0=yd0
    )


@pytest.fixture(scope="module")
def rollouts():
    """float32 rollouts of every formulation with every solver (one compile per pair)."""
    out = {}
    for form in dmp.FORMULATIONS:
        base = dmp.Config(n_dims=D, n_basis=K, formulation=form, dt=0.01, n_steps=300)
        p = _params(base)
        for solver in dmp.SOLVERS:
            config = base.replace(solver=solver)
            out[form, solver] = (config, p, jax.jit(dmp.rollout, static_argnums=0)(config, p))
    return out


@pytest.mark.parametrize("form", dmp.FORMULATIONS)
def test_goal_reached(rollouts, form):
    config, p, traj = rollouts[form, "scan"]
    assert traj.y.shape == (config.n_steps + 1, D) and traj.yd.shape == (config.n_steps + 1, D)
    np.testing.assert_allclose(traj.y[0], Y0)
    np.testing.assert_allclose(traj.yd[0], p.yd0, atol=1e-6)
    assert np.max(np.abs(traj.y[-1] - GOAL)) < 1e-3  # t = 3 τ
    assert np.max(np.abs(traj.yd[-1])) < 1e-2


@pytest.mark.parametrize("form", dmp.FORMULATIONS)
def test_parallel_and_closed_form_equal_scan(rollouts, form):
    ref = rollouts[form, "scan"][2]
    span = float(np.max(np.abs(ref.y)))
    for solver in ("parallel", "linear"):
        got = rollouts[form, solver][2]
        np.testing.assert_allclose(got.y, ref.y, rtol=1e-5, atol=1e-5 * span)
        np.testing.assert_allclose(got.yd, ref.yd, rtol=1e-5, atol=1e-5 * float(np.max(np.abs(ref.yd))))


def test_integrators_converge_to_exact(x64):
    """RK4 and semi-implicit Euler approach the exact discretisation as Δt shrinks."""
    errors = {}
    for dt in (0.01, 0.0025):
        n = round(1.0 / dt)
        exact = dmp.Config(n_dims=D, n_basis=K, dt=dt, n_steps=n)
        p = _params(exact, dtype=np.float64)
        ref = dmp.rollout(exact, p).y
        for integ in ("rk4", "euler"):
            got = dmp.rollout(exact.replace(integrator=integ), p).y
            errors[integ, dt] = float(np.max(np.abs(got - ref)))
    # exact (midpoint input) and RK4 are both 2nd order or better in the forcing; Euler is 1st order
    assert errors["rk4", 0.0025] < errors["rk4", 0.01] / 8
    assert errors["euler", 0.0025] < errors["euler", 0.01] / 3
    assert errors["rk4", 0.01] < 1e-3


def test_rollout_batch_equals_loop():
    """rollout_batch (vmap) of every solver equals one rollout per instance (``lax.map`` of the
    plain scan solver: a loop), with τ shared by the batch (its work done once) and per episode.
    One compiled call (the solvers agree to 1e-5 among themselves: test above)."""
    config = dmp.Config(n_dims=2, n_basis=5, formulation="pastor", dt=0.02, n_steps=60)
    rng = np.random.default_rng(3)
    p = dmp.make_params(config, np.zeros((2, 5), np.float32), [0.0, 0.5], [1.0, -0.5], tau=1.0, yd0=[0.2, 0.0])
    weights = jnp.asarray(rng.normal(size=(3, 2, 5)) * 30, jnp.float32)
    goals = jnp.asarray(rng.normal(size=(3, 2)), jnp.float32)
    taus = jnp.asarray([0.8, 1.0, 1.2], jnp.float32)

    def loop(weights, goals, tau):
        one = lambda a: dmp.rollout(config, p.replace(weights=a[0], goal=a[1], tau=a[2])).y  # noqa: E731
        return jax.lax.map(one, (weights, goals, tau))

    @jax.jit
    def batch_and_loop(weights, goals, taus):
        shared = p.replace(weights=weights, goal=goals)  # tau, y0, yd0, amplitude shared by the batch
        out = {}
        for name, batch, tau in (
            ("shared", shared, jnp.full(3, p.tau)),
            ("per-episode", shared.replace(tau=taus), taus),
        ):
            reference = loop(weights, goals, tau)
            for solver in dmp.SOLVERS:
                out[solver, name] = (dmp.rollout_batch(config.replace(solver=solver), batch).y, reference)
            # time last: the GEMM of the closed form (shared τ), a transposed result (per episode)
            got = dmp.rollout_batch(config.replace(solver="linear"), batch, layout="bdt").y
            out["linear bdt", name] = (jnp.swapaxes(got, 1, 2), reference)
        linear = config.replace(solver="linear")
        basis = dmp.linear_basis(linear, p.tau)
        out["linear bdt, basis given", "shared"] = (
            jnp.swapaxes(dmp.rollout_batch(linear, shared, layout="bdt", basis=basis).y, 1, 2),
            out["linear", "shared"][0],
        )
        out["linear btd, basis given", "shared"] = (
            dmp.rollout_batch(linear, shared, basis=basis).y,
            out["linear", "shared"][0],
        )
        return out

    for (solver, name), (got, reference) in batch_and_loop(weights, goals, taus).items():
        assert got.shape == (3, config.n_steps + 1, 2), (solver, name)
        np.testing.assert_allclose(got, reference, rtol=1e-5, atol=1e-5, err_msg=f"{solver}, {name} tau")


@pytest.mark.parametrize(("dtype", "form"), [("float32", "amplitude"), ("float64", "pastor")])
def test_closed_form_gemm_equals_per_trajectory(dtype, form):
    """layout="bdt" with a shared τ (one GEMM per output over all B·D rows) equals the
    per-trajectory closed form, positions and velocities, to float rounding (the amplitude and
    the Pastor term are the θ entries the Schaal form lacks)."""
    config = dmp.Config(n_dims=2, n_basis=4, formulation=form, dt=0.02, n_steps=60, solver="linear")
    rng = np.random.default_rng(11)
    b = 3
    with float64() if dtype == "float64" else contextlib.nullcontext():
        p = dmp.Params(
            weights=jnp.asarray(rng.normal(size=(b, 2, 4)) * 40, dtype),
            y0=jnp.asarray(rng.normal(size=(b, 2)), dtype),
            goal=jnp.asarray(rng.normal(size=(b, 2)), dtype),
            tau=jnp.asarray(0.9, dtype),
            amplitude=jnp.asarray(rng.uniform(0.5, 2.0, size=(b, 2)), dtype),
            yd0=jnp.asarray(rng.normal(size=(b, 2)), dtype),
        )
        gemm, per_trajectory = jax.jit(
            lambda p: (dmp.rollout_batch(config, p, layout="bdt"), dmp.rollout_batch(config, p))
        )(p)
    assert gemm.y.dtype == dtype and gemm.y.shape == gemm.yd.shape == (b, 2, config.n_steps + 1)
    rtol = 1e-5 if dtype == "float32" else 1e-12
    for got, want in ((gemm.y, per_trajectory.y), (gemm.yd, per_trajectory.yd)):
        want = np.swapaxes(want, 1, 2)
        np.testing.assert_allclose(got, want, rtol=rtol, atol=rtol * float(np.max(np.abs(want))))


def test_closed_form_batch_is_one_gemm_per_output():
    """With a shared τ and the basis given, layout="bdt" is two (B·D, K + 4) @ (K + 4, N + 1)
    products and nothing that transposes or copies the trajectories."""
    config = dmp.Config(n_dims=3, n_basis=5, dt=0.02, n_steps=60, solver="linear")
    b = 4
    p = dmp.default_params(config).replace(weights=jnp.zeros((b, 3, 5)), goal=jnp.ones((b, 3)))
    basis = jax.eval_shape(lambda tau: dmp.linear_basis(config, tau), p.tau)
    assert basis.shape == (2, 5 + 4, 61)
    jaxpr = jax.make_jaxpr(lambda p, basis: dmp.rollout_batch(config, p, layout="bdt", basis=basis))(p, basis)
    eqns = jaxpr.jaxpr.eqns
    dots = [e for e in eqns if e.primitive.name == "dot_general"]
    assert [tuple(e.invars[0].aval.shape) + tuple(e.outvars[0].aval.shape) for e in dots] == [(b * 3, 9, b * 3, 61)] * 2
    big = [e for e in eqns if any(np.prod(v.aval.shape) >= b * 3 * 61 for v in e.outvars)]
    assert {e.primitive.name for e in big} <= {"dot_general", "reshape"}, [e.primitive.name for e in big]


@pytest.mark.parametrize("form", ["schaal", "pastor", "amplitude"])
def test_imitation_round_trip(x64, form):
    # 3 τ, so that the demo ends at rest at its goal (imitate takes g = demo[-1])
    config = dmp.Config(n_dims=D, n_basis=K, formulation=form, dt=0.004, n_steps=750, solver="linear")
    p = _params(config, seed=5, dtype=np.float64, yd0=0.0)
    if form == "amplitude":
        p = p.replace(amplitude=jnp.abs(p.goal - p.y0))  # the default amplitude of imitate
    demo = dmp.rollout(config, p).y
    span = float(np.max(np.abs(demo)))
    learned = dmp.imitate(config, demo, tau=1.0, method="ridge", regularization=1e-10)
    np.testing.assert_allclose(learned.goal, p.goal, atol=1e-3)
    again = dmp.rollout(config, learned).y
    assert float(np.max(np.abs(again - demo))) < 1e-3 * span
    # per-basis LWR is a local approximation of the same fit: close, not exact
    lwr = dmp.rollout(config, dmp.imitate(config, demo, tau=1.0, method="lwr")).y
    assert float(np.max(np.abs(lwr - demo))) < 5e-2 * span


def test_imitate_batch_and_smooth_demo():
    config = dmp.Config(n_dims=2, n_basis=20, dt=0.01, n_steps=100)
    t = np.linspace(0.0, 1.0, 101)
    s = 10 * t**3 - 15 * t**4 + 6 * t**5  # minimum jerk from 0 to 1
    demos = np.stack([np.stack([s, 2 * s**2], axis=1), np.stack([-s, np.sin(3 * s)], axis=1)]).astype(np.float32)
    learned = dmp.imitate_batch(config, demos)  # the default method: ridge
    assert learned.weights.shape == (2, 2, 20) and learned.tau.shape == (2,)
    out = dmp.rollout_batch(config, learned)
    ridge_error = float(np.max(np.abs(out.y - demos)))
    assert ridge_error < 1e-3
    one = dmp.imitate(config, demos[1], method="ridge")
    # the ridge system is ill-conditioned in float32 (overlap 0.8): compare what the weights do
    np.testing.assert_allclose(dmp.rollout(config, one).y, out.y[1], atol=1e-5)
    np.testing.assert_allclose(
        one.weights, learned.weights[1], rtol=1e-3, atol=1e-3 * float(np.max(np.abs(one.weights)))
    )
    # per-basis LWR ignores the overlap of the basis functions: ≈ 20 % of the span off (why ridge is the default)
    lwr = dmp.rollout_batch(config, dmp.imitate_batch(config, demos, method="lwr"))
    assert float(np.max(np.abs(lwr.y - demos))) > 50 * ridge_error


def test_gradients_match_finite_differences(x64):
    config = dmp.Config(n_dims=2, n_basis=5, dt=0.01, n_steps=60, formulation="pastor")
    w = np.random.default_rng(2).normal(size=(2, 5)) * 20
    p = dmp.make_params(config, w, [0.0, 0.5], [1.0, -0.5], tau=0.6)  # τ = N Δt (check_grid)
    target = jnp.linspace(0.0, 1.0, config.n_steps + 1)

    def loss(weights, goal, tau):
        traj = dmp.rollout(config, p.replace(weights=weights, goal=goal, tau=tau))
        return jnp.sum((traj.y[:, 0] - target) ** 2) + jnp.sum(traj.yd[:, 1] ** 2) * 1e-3

    grads = jax.grad(loss, argnums=(0, 1, 2))(p.weights, p.goal, p.tau)
    loss = jax.jit(loss)
    eps = 1e-6
    for which, (value, grad) in enumerate(zip((p.weights, p.goal, p.tau), grads, strict=True)):
        flat = np.asarray(value, np.float64).ravel()
        fd = np.empty_like(flat)
        for i in range(flat.size):
            up, down = flat.copy(), flat.copy()
            up[i] += eps
            down[i] -= eps
            args = [p.weights, p.goal, p.tau]
            args[which] = jnp.asarray(up.reshape(np.shape(value)))
            f_up = loss(*args)
            args[which] = jnp.asarray(down.reshape(np.shape(value)))
            fd[i] = (f_up - loss(*args)) / (2 * eps)
        np.testing.assert_allclose(np.ravel(grad), fd, rtol=1e-6, atol=1e-8)


@pytest.mark.parametrize("smooth_scaling", [False, True])
def test_matches_movement_primitives(x64, smooth_scaling):
    """movement_primitives' DMP (Schaal form; with smooth_scaling the Pastor form), mapped as the
    module docstring says: its constants are our defaults (α_x = −ln 0.01, centres at the phase of
    equally spaced times, phase_end = 0.01, overlap 0.8) and ``phase_lead=1`` reproduces its
    steppers, which evaluate the forcing term at the end of each step, to float64 rounding."""
    pytest.importorskip("pytransform3d")
    from movement_primitives.dmp import DMP

    dt, tau = 0.01, 1.0
    rng = np.random.default_rng(7)
    w = rng.normal(size=(D, K)) * 100
    form = "pastor" if smooth_scaling else "schaal"
    for integrator in ("rk4", "euler"):
        peer = DMP(n_dims=D, execution_time=tau, dt=dt, n_weights_per_dim=K, int_dt=dt, smooth_scaling=smooth_scaling)
        peer.configure(start_y=Y0, goal_y=GOAL)
        peer.set_weights(w.ravel())
        _, y_peer = peer.open_loop(step_function=integrator)
        config = dmp.Config(
            n_dims=D, n_basis=K, formulation=form, dt=dt, n_steps=len(y_peer) - 1, integrator=integrator, phase_lead=1
        )
        p = dmp.make_params(config, w, Y0, GOAL, tau=tau)
        np.testing.assert_allclose(dmp.rollout(config, p).y, y_peer, rtol=1e-10, atol=1e-10)
        if integrator == "rk4":  # the continuous-time solutions agree to O(Δt) without the phase lead
            ours = dmp.rollout(config.replace(integrator="exact", phase_lead=0), p).y
            assert float(np.max(np.abs(ours - y_peer))) < 4e-2 * float(np.max(np.abs(y_peer)))  # Δt = 0.01


def test_phase_lead_shifts_every_solver_and_imitation(x64):
    """phase_lead = 1 is one time shift of the forcing phase, the same in all solvers and in imitate."""
    config = dmp.Config(n_dims=2, n_basis=5, formulation="pastor", dt=0.02, n_steps=60, phase_lead=1)
    long = config.replace(dt=0.01, n_steps=300, solver="linear")  # 3 τ: the demo ends at rest at its goal
    w = np.random.default_rng(4).normal(size=(2, 5)) * 30
    p = dmp.make_params(config, w, [0.0, 0.5], [1.0, -0.5], tau=1.0)

    @jax.jit
    def run(p):
        out = {solver: dmp.rollout(config.replace(solver=solver), p).y for solver in dmp.SOLVERS}
        out["no lead"] = dmp.rollout(config.replace(phase_lead=0), p).y
        out["demo"] = demo = dmp.rollout(long, p).y
        learned = dmp.imitate(long, demo, tau=1.0, regularization=1e-12)
        out["again"] = dmp.rollout(long, learned).y
        out["w"] = learned.weights
        out["w without lead"] = dmp.imitate(long.replace(phase_lead=0), demo, tau=1.0, regularization=1e-12).weights
        return out

    out = run(p)
    for solver in ("parallel", "linear"):
        np.testing.assert_allclose(out[solver], out["scan"], rtol=1e-9, atol=1e-9)
    assert float(np.max(np.abs(out["no lead"] - out["scan"]))) > 1e-3
    np.testing.assert_allclose(dmp.forcing_phase(config, p.tau, 0.1), dmp.phase(config, p.tau, 0.1 + config.dt))
    # imitation fits the forcing term at the phase the rollout uses: it reproduces the demo and
    # recovers the weights (up to the finite differences), which the phase of t_n itself does not
    assert float(np.max(np.abs(out["again"] - out["demo"]))) < 1e-3 * float(np.max(np.abs(out["demo"])))
    assert float(np.max(np.abs(out["w"] - w))) < 0.25 * float(np.max(np.abs(out["w without lead"] - w)))


def test_features_and_coupling(rollouts):
    config, p, traj = rollouts["pastor", "scan"]
    n = 40
    x = dmp.phase(config, p.tau, n * config.dt)
    y, z = traj.y[n], p.tau * traj.yd[n]
    phi, k = dmp.features(config, p, y, z, x)
    assert phi.shape == (D, K) and k.shape == (D,)
    np.testing.assert_allclose(
        jnp.sum(phi * p.weights, axis=1) + k, dmp.acceleration(config, p, y, z, x), rtol=1e-5, atol=1e-4
    )
    c = jnp.asarray([1.0, -2.0, 0.5], jnp.float32)
    np.testing.assert_allclose(
        dmp.acceleration(config, p, y, z, x, c) - dmp.acceleration(config, p, y, z, x), c, rtol=1e-5, atol=1e-4
    )
    # a constant coupling acceleration shifts the attractor: the steady state solves α_zβ_z(g − y) + τ²c = 0
    state = dmp.initial_state(config, p)
    run = jax.jit(lambda s: jax.lax.fori_loop(0, 600, lambda _, s: dmp.step(config, p, s, c), s))
    final = run(state)
    shift = p.tau**2 * c / (config.alpha_z * config.beta_z)
    np.testing.assert_allclose(final.y, p.goal + shift, atol=1e-4)


def test_vectors_round_trip(rollouts):
    config, p, _ = rollouts["schaal", "scan"]
    fields = ("weights", "goal", "tau")
    v = dmp.to_vector(p, fields)
    assert v.shape == (dmp.vector_size(config, fields),) == (D * K + D + 1,)
    back = dmp.from_vector(config, v * 2, p, fields)
    np.testing.assert_allclose(back.weights, 2 * p.weights)
    np.testing.assert_allclose(back.tau, 2 * p.tau)
    np.testing.assert_allclose(back.y0, p.y0)
    assert dmp.vector_size(config) == D * K


def test_presets():
    # the library's textbook constants are dmp.Config's defaults
    assert dmp.SCHAAL.config(D) == dmp.Config(n_dims=D, n_basis=10) and dmp.SCHAAL.tau == 1.0
    # a task's constants live with the tasks: thesis Table 8.5, Table 8.2, the grasping spec
    config = dmp_presets.BALANCE_4LINK.config(4, dt=0.01, n_steps=500)
    assert (config.formulation, config.n_basis, config.alpha_z, config.beta_z, config.alpha_x) == (
        "pastor",
        10,
        5.0,
        5.0,
        1.0,
    )
    assert (config.n_dims, config.dt, config.n_steps, dmp_presets.BALANCE_4LINK.tau) == (4, 0.01, 500, 1.0)
    via = dmp_presets.VIA_POINT
    assert (via.formulation, via.alpha_z, via.beta_z, via.alpha_x, via.tau) == ("pastor", 2.0, 0.9, 1.0, 0.1)
    assert dmp.vector_size(via.config(1), ("weights",)) + 2 * 1 == 12  # K·D + 2D of Ch. 8
    grasp = dmp_presets.GRASP.config(3, n_basis=20)  # an override replaces the preset's own constant
    assert (grasp.formulation, grasp.n_basis, grasp.alpha_x, dmp_presets.GRASP.tau) == ("amplitude", 20, 4.6, 3.0)
    with pytest.raises(ValueError, match=r"\['tau'\] are not dmp.Config fields.*preset.replace\(tau=...\)"):
        via.config(1, tau=0.2)
    with pytest.raises(ValueError, match=r"\['n_step'\] are not dmp.Config fields; allowed: .*n_steps"):
        via.config(1, n_step=10)
    with pytest.raises(ValueError, match="dmp.Preset.tau=0.0 must be a positive finite number"):
        via.replace(tau=0.0)
    with pytest.raises(ValueError, match="dmp.Preset.formulation='ijspeert' is not known; allowed: schaal"):
        dmp.Preset(formulation="ijspeert")


def test_bad_input():
    config = dmp.Config(n_dims=D, n_basis=K)
    with pytest.raises(ValueError, match=r"weights has shape \(3, 9\)"):
        dmp.rollout(config, dmp.default_params(config).replace(weights=jnp.zeros((3, 9))))
    with pytest.raises(ValueError, match="goal has shape"):
        dmp.make_params(config, np.zeros((D, K)), 0.0, np.zeros(4))
    with pytest.raises(ValueError, match="tau"):
        dmp.make_params(config, np.zeros((D, K)), 0.0, 1.0, tau=0.0)
    with pytest.raises(ValueError, match="tau"):
        dmp.rollout(config, dmp.default_params(config, tau=-1.0))
    # τ ending the movement within a fraction of a step (issue 26): refused, not a NaN rollout
    with pytest.raises(ValueError, match=r"below α_z·dt/25000 = 1e-05 s.*allowed: tau ≥ 1e-05"):
        dmp.rollout(config, dmp.default_params(config, tau=3e-6))
    assert np.all(np.isfinite(np.asarray(dmp.rollout(config, dmp.default_params(config, tau=1e-5)).y)))
    # τ huge (10⁶ s on a 1 s grid, issue 26): refused, the rollout would stop before the movement ends
    with pytest.raises(ValueError, match=r"n_steps=100 with dt=0.01 covers 1 s, but with tau=1e\+06.*n_steps ≥ 1"):
        dmp.rollout(config, dmp.default_params(config, tau=1e6))
    with pytest.raises(ValueError, match="at least max"):
        dmp.imitate(config, np.zeros((5, D)))
    with pytest.raises(ValueError, match=r"expected \(T, 3\)"):
        dmp.imitate(config, np.zeros((50, 2)))
    with pytest.raises(ValueError, match="method"):
        dmp.imitate(config, np.zeros((50, D)), method="gp")
    with pytest.raises(ValueError, match="formulation='ijspeert'"):
        dmp.Config(n_dims=D, n_basis=K, formulation="ijspeert")
    with pytest.raises(ValueError, match="needs solver='scan'"):
        dmp.Config(n_dims=D, n_basis=K, solver="parallel", integrator="rk4")
    with pytest.raises(ValueError, match="n_basis=1"):
        dmp.Config(n_dims=D, n_basis=1)
    with pytest.raises(ValueError, match="fields"):
        dmp.to_vector(dmp.default_params(config), ("weights", "nope"))
    with pytest.raises(ValueError, match="no field of params has a batch axis"):
        dmp.rollout_batch(config, dmp.default_params(config))
    batch = dmp.default_params(config).replace(goal=jnp.ones((2, D)))
    with pytest.raises(ValueError, match="layout='tbd' is not known; allowed: btd, bdt"):
        dmp.rollout_batch(config, batch, layout="tbd")
    linear = config.replace(solver="linear")
    basis = jnp.zeros((2, K + 4, linear.n_steps + 1))
    with pytest.raises(ValueError, match=r"basis of shape \(2, 14, 101\) with solver='scan'.* needs solver='linear'"):
        dmp.rollout_batch(config, batch, basis=basis)
    with pytest.raises(ValueError, match=r"tau of shape \(2,\); a basis needs .* one shared tau"):
        dmp.rollout_batch(linear, batch.replace(tau=jnp.ones(2)), basis=basis)
    with pytest.raises(ValueError, match=r"basis of shape \(14, 101\).* shape \(2, 14, 101\)"):
        dmp.rollout_batch(linear, batch, basis=basis[0])
    with pytest.raises(ValueError, match=r"linear_basis: tau has shape \(2,\); expected \(\)"):
        dmp.linear_basis(linear, jnp.ones(2))
    with pytest.raises(ValueError, match="linear_basis: tau=.* must be positive"):
        dmp.linear_basis(linear, 0.0)
    # a grid shorter than the movement (t_end = τ for the default constants)
    with pytest.raises(ValueError, match=r"n_steps=100 with dt=0.01 covers 1 s.* 2 s.* n_steps ≥ 200"):
        dmp.make_params(config, np.zeros((D, K)), 0.0, 1.0, tau=2.0)
    pastor = dmp.Config(n_dims=D, n_basis=K, formulation="pastor", alpha_x=1.0)
    with pytest.raises(ValueError, match=r"n_steps=100 .* n_steps ≥ 461"):  # α_x = 1: t_end = τ ln 100
        dmp.rollout(pastor, dmp.default_params(pastor, tau=1.0))
    with pytest.raises(ValueError, match="phase_lead=-1"):
        dmp.Config(n_dims=D, n_basis=K, phase_lead=-1)


def test_default_dtype_follows_x64():
    """default_params (and integer inputs) take JAX's default float; an explicit dtype wins."""
    config = dmp.Config(n_dims=D, n_basis=K)
    leaves = lambda p: jax.tree_util.tree_leaves(p)  # noqa: E731
    assert all(leaf.dtype == jnp.float32 for leaf in leaves(dmp.default_params(config)))
    assert dmp.make_params(config, np.zeros((D, K), int), 0.0, 1.0).weights.dtype == jnp.float32
    with float64():
        assert all(leaf.dtype == jnp.float64 for leaf in leaves(dmp.default_params(config)))
        assert all(leaf.dtype == jnp.float32 for leaf in leaves(dmp.default_params(config, dtype=jnp.float32)))
        assert dmp.make_params(config, np.zeros((D, K), int), 0.0, 1.0).weights.dtype == jnp.float64
        assert dmp.basis_centers_widths(config)[0].dtype == jnp.float64
