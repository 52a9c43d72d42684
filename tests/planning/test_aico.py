"""AICO (mpjax.planning.aico): LQR equivalence, pendulum swing-up vs iLQR, limits, damping, vmap."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mpjax.dynamics import pendulum
from mpjax.planning import aico
from tests.conftest import float64

DT, T_VIA = 0.01, 50


def _rel(a, b) -> float:
    """‖a − b‖ / ‖b‖ over a whole trajectory array."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def _double_integrator():
    A = np.array([[1.0, DT], [0.0, 1.0]])
    B = np.array([[0.5 * DT * DT], [DT]])
    return A, B


def _via_cost(x, u, t):
    c = 0.005 * jnp.sum(u**2)
    c = c + jnp.where(t == 30, 1e5 * (x[0] + 0.2) ** 2, 0.0)
    return c + jnp.where(t == T_VIA, 1e5 * (x[0] - 1.0) ** 2 + 1e4 * x[1] ** 2, 0.0)


def _riccati(A, B, Rs, rs, H):
    """Finite-horizon LQR for Σ xᵀR_t x − 2 r_tᵀx + uᵀHu: gains K_t, offsets k_t (u = k + K x)."""
    T = len(Rs) - 1
    P, p = Rs[T].copy(), rs[T].copy()
    K, k = [None] * T, [None] * T
    for t in range(T - 1, -1, -1):
        M = H + B.T @ P @ B
        K[t] = -np.linalg.solve(M, B.T @ P @ A)
        k[t] = np.linalg.solve(M, B.T @ p)
        P, p = Rs[t] + A.T @ P @ A + A.T @ P @ B @ K[t], rs[t] + (A + B @ K[t]).T @ p
    return np.array(K), np.array(k)


def test_lqg_controller_equals_riccati():
    A, B = _double_integrator()
    Rs = [np.zeros((2, 2)) for _ in range(T_VIA + 1)]
    rs = [np.zeros(2) for _ in range(T_VIA + 1)]
    Rs[30], rs[30] = np.diag([1e5, 0.0]), np.array([-0.2e5, 0.0])
    Rs[T_VIA], rs[T_VIA] = np.diag([1e5, 1e4]), np.array([1e5, 0.0])
    K, k = _riccati(A, B, Rs, rs, np.array([[0.005]]))
    plans = {}
    with float64():
        dyn = lambda x, u: jnp.asarray(A) @ x + jnp.asarray(B) @ u  # noqa: E731
        params = aico.default_params(2, dtype=jnp.float64)
        for sweep in ("sequential", "parallel"):
            plans[sweep] = plan = aico.solve(
                aico.Config(sweep=sweep),
                params,
                dyn,
                _via_cost,
                jnp.zeros(2),
                jnp.zeros((T_VIA + 1, 2)),
                jnp.zeros((T_VIA, 1)),
            )
            gains, offsets = np.asarray(plan.controller.gains), np.asarray(plan.controller.offsets)
            scale = np.abs(K).max()
            assert np.abs(gains - K).max() <= 1e-6 * scale
            assert np.abs(offsets - k).max() <= 1e-6 * np.abs(k).max()
            assert bool(plan.converged) and int(plan.iterations) == 2  # linear: the second iteration repeats the first
    # the parallel-in-time sweeps (associative scans) give the sequential plan to 1e-9
    seq, par = plans["sequential"], plans["parallel"]
    for x, y in (
        (par.controller.gains, seq.controller.gains),
        (par.controller.offsets, seq.controller.offsets),
        (par.states, seq.states),
    ):
        assert _rel(x, y) <= 1e-9


def test_forward_messages_propagate_the_gaussian_exactly():
    """S_{t+1}, s_{t+1} of the corrected Eqs. 8.19–8.21 equal the moment-form propagation."""
    rng = np.random.default_rng(0)
    n = 3
    A = rng.normal(size=(n, n)) + 2 * np.eye(n)
    Qbar = np.eye(n) * 0.3 + 0.1 * np.ones((n, n))
    ahat = rng.normal(size=n)
    R, r = np.diag([0.5, 0.0, 1.0]), rng.normal(size=n)
    with float64():
        Sx, sx = aico._forward(
            jnp.asarray(A)[None],
            jnp.asarray(Qbar)[None],
            jnp.asarray(ahat)[None],
            jnp.asarray(np.stack([R, R])),
            jnp.asarray(np.stack([r, r])),
            jnp.zeros(n),
            1.0,
        )
    # Moment form from S̄₀ = S₀ + R, S₀ = I (initial_precision 1), s₀ = 0.
    Sbar = np.eye(n) + R
    cov = np.linalg.inv(Sbar)
    Sigma = A @ cov @ A.T + Qbar
    mean = A @ cov @ r + ahat
    np.testing.assert_allclose(np.asarray(Sx[1]), np.linalg.inv(Sigma), rtol=1e-10)
    np.testing.assert_allclose(np.asarray(sx[1]), np.linalg.inv(Sigma) @ mean, rtol=1e-10)


# ---------------------------------------------------------------------------------------
# Pendulum swing-up: AICO against an iLQR written here

SWING_T, SWING_DT = 100, 0.02


def _pendulum_problem():
    model = pendulum.default_params(jnp.float64)

    def dyn(x, u):  # RK4, zero-order hold
        f = lambda x: pendulum.derivative(model, x, u)  # noqa: E731
        k1 = f(x)
        k2 = f(x + 0.5 * SWING_DT * k1)
        k3 = f(x + 0.5 * SWING_DT * k2)
        k4 = f(x + SWING_DT * k3)
        return x + SWING_DT / 6 * (k1 + 2 * k2 + 2 * k3 + k4)

    def cost(x, u, t):
        running = 1e-2 * jnp.sum(u**2) + 1e-2 * x[0] ** 2
        final = 1e3 * x[0] ** 2 + 1e2 * x[1] ** 2
        return jnp.where(t == SWING_T, final, running)

    return dyn, cost


def _ilqr(dyn, cost, x0, us, iterations=200):
    """Plain iLQR with a backtracking line search (float64 reference)."""
    T = us.shape[0]
    ts = jnp.arange(T + 1)

    def roll(x0, us, xs_ref=None, k=None, K=None, alpha=1.0):
        def step(x, inp):
            _, u, xr, kk, KK = inp
            u = u + alpha * kk + KK @ (x - xr)
            xn = dyn(x, u)
            return xn, (xn, u)

        xr = jnp.zeros((T, x0.shape[0])) if xs_ref is None else xs_ref[:-1]
        k = jnp.zeros_like(us) if k is None else k
        K = jnp.zeros((T, us.shape[1], x0.shape[0])) if K is None else K
        _, (xs, us) = jax.lax.scan(step, x0, (ts[:-1], us, xr, k, K))
        return jnp.concatenate([x0[None], xs]), us

    def total(xs, us):
        ua = jnp.concatenate([us, jnp.zeros_like(us[:1])])
        return jnp.sum(jax.vmap(cost)(xs, ua, ts))

    @jax.jit
    def backward(xs, us):
        ua = jnp.concatenate([us, jnp.zeros_like(us[:1])])
        fx, fu = jax.vmap(jax.jacfwd(dyn, argnums=(0, 1)))(xs[:-1], us)
        lx, lu = jax.vmap(jax.grad(cost, argnums=(0, 1)))(xs, ua, ts)
        lxx = jax.vmap(jax.hessian(cost, 0))(xs, ua, ts)
        luu = jax.vmap(jax.hessian(cost, 1))(xs, ua, ts)

        def step(carry, inp):
            Vx, Vxx = carry
            A, B, qx, qu, qxx, quu = inp
            Qx, Qu = qx + A.T @ Vx, qu + B.T @ Vx
            Qxx, Quu, Qux = qxx + A.T @ Vxx @ A, quu + B.T @ Vxx @ B, B.T @ Vxx @ A
            k, K = -jnp.linalg.solve(Quu, Qu), -jnp.linalg.solve(Quu, Qux)
            Vx = Qx + K.T @ Quu @ k + K.T @ Qu + Qux.T @ k
            Vxx = Qxx + K.T @ Quu @ K + K.T @ Qux + Qux.T @ K
            return (Vx, 0.5 * (Vxx + Vxx.T)), (k, K)

        _, (k, K) = jax.lax.scan(step, (lx[-1], lxx[-1]), (fx, fu, lx[:-1], lu[:-1], lxx[:-1], luu[:-1]), reverse=True)
        return k, K

    roll_j = jax.jit(roll)
    xs, us = roll_j(x0, us)
    J = float(total(xs, us))
    for _ in range(iterations):
        k, K = backward(xs, us)
        for alpha in 0.5 ** np.arange(12):
            xn, un = roll_j(x0, us, xs, k, K, alpha)
            Jn = float(total(xn, un))
            if Jn < J:
                break
        if not Jn < J or (J - Jn) < 1e-10 * abs(J):
            break
        xs, us, J = xn, un, Jn
    return J


@pytest.fixture(scope="module")
def swing_up():
    with float64():
        dyn, cost = _pendulum_problem()
        x0 = jnp.array([jnp.pi, 0.0])
        us0 = jnp.zeros((SWING_T, 1))
        xs0 = jnp.tile(x0, (SWING_T + 1, 1))
        reference = _ilqr(dyn, cost, x0, us0)
        plans = {}
        solve = jax.jit(lambda p, cfg: aico.solve(cfg, p, dyn, cost, x0, xs0, us0), static_argnums=1)
        for eta in (1.0, 0.5):
            params = aico.default_params(2, damping=eta, tolerance=1e-9, dtype=jnp.float64)
            plans[eta] = solve(params, aico.Config(max_iterations=100, rollout="nonlinear"))
        # Algorithm 2 as written: the next linearisation point is the rollout of the linearised model.
        params = aico.default_params(2, damping=0.5, tolerance=1e-9, dtype=jnp.float64)
        plans["linearized"] = solve(params, aico.Config(max_iterations=150, rollout="linearized"))
    return dict(reference=reference, plans=plans, dyn=dyn, cost=cost, x0=x0, xs0=xs0, us0=us0)


@pytest.mark.parametrize("variant", [1.0, 0.5, "linearized"])
def test_pendulum_swing_up_matches_ilqr(swing_up, variant):
    plan = swing_up["plans"][variant]
    assert bool(plan.converged) and not bool(plan.nonfinite)
    assert float(plan.cost) == pytest.approx(swing_up["reference"], rel=0.01)
    assert abs(float(plan.states[-1, 0])) < 0.05  # upright at the end


def test_damping_makes_the_cost_monotone(swing_up):
    costs = np.asarray(swing_up["plans"][0.5].costs)
    costs = costs[np.isfinite(costs)]
    assert len(costs) > 3
    assert np.all(np.diff(costs) <= 1e-6 * np.abs(costs[1:]))


@pytest.fixture(scope="module")
def limited_solve(swing_up):
    """One compiled swing-up solve with the torque limits as an argument (shared by the limit tests)."""
    dyn, cost, x0, xs0, us0 = (swing_up[k] for k in ("dyn", "cost", "x0", "xs0", "us0"))
    cfg = aico.Config(max_iterations=150, rollout="nonlinear")
    solve = jax.jit(lambda p, lim: aico.solve(cfg, p, dyn, cost, x0, xs0, us0, lim))

    @functools.cache
    def plan(limit: float):
        with float64():
            limits = aico.make_limits(2, 1, u_low=-limit, u_high=limit, u_weight=1e4, dtype=jnp.float64)
            params = aico.default_params(2, damping=0.5, tolerance=1e-9, dtype=jnp.float64)
            return solve(params, limits)

    return plan


def _loose_limit(swing_up) -> float:
    """60 % of the free plan's largest torque: the free plan exceeds it."""
    return 0.6 * float(np.abs(np.asarray(swing_up["plans"][0.5].controls)).max())


def test_torque_limits_are_respected(swing_up, limited_solve):
    free = swing_up["plans"][0.5]
    limit = _loose_limit(swing_up)
    plan = limited_solve(limit)
    u = np.asarray(plan.controls)
    assert np.abs(u).max() <= limit * 1.01  # switched penalty of Eq. 8.17: violations vanish to ~w⁻¹
    assert float(plan.cost) >= float(free.cost)  # the constrained optimum costs more


def test_torque_limits_tighter_than_gravity_give_a_finite_plan_within_them(swing_up, limited_solve):
    """Issue 26 edge case: |u| ≤ 1 N·m where gravity pulls with up to m·g = 9.81 N·m (the
    pendulum held level), so no torque can hold the pendulum anywhere but near the vertical, and
    in the 2 s horizon (1.4 natural periods) pumping cannot gain the 2·m·g = 19.6 J to the top.
    The plan must stay finite, keep the limit, and end with a stated reason, not silently."""
    plan = limited_solve(1.0)
    finite = [plan.states, plan.controls, plan.cost, plan.executed_states, plan.executed_cost]
    finite += jax.tree_util.tree_leaves(plan.controller)
    assert all(bool(np.all(np.isfinite(np.asarray(v)))) for v in finite)
    assert not bool(plan.nonfinite)
    assert bool(plan.converged) or bool(plan.stalled)  # the stop reason is reported
    assert np.abs(np.asarray(plan.controls)).max() <= 1.01
    assert abs(float(plan.states[-1, 0])) > 1.0  # not upright: the limit is binding
    assert float(plan.cost) > float(limited_solve(_loose_limit(swing_up)).cost)


def _via_problem(goal):
    A, B = _double_integrator()
    dyn = lambda x, u: jnp.asarray(A, x.dtype) @ x + jnp.asarray(B, x.dtype) @ u  # noqa: E731

    def cost(x, u, t):
        c = 0.005 * jnp.sum(u**2) + jnp.where(t == 30, 1e3 * (x[0] - goal) ** 2, 0.0)
        return c + jnp.where(t == T_VIA, 1e3 * (x[0] - 1.0) ** 2 + 1e2 * x[1] ** 2, 0.0)

    return dyn, cost


def _via_start():
    """``(x0, initial states, initial controls)`` of the via-point plans."""
    return jnp.zeros(2), jnp.zeros((T_VIA + 1, 2)), jnp.zeros((T_VIA, 1))


def _solve_via(goal):
    dyn, cost = _via_problem(goal)
    return aico.solve(aico.Config(), aico.default_params(2), dyn, cost, *_via_start())


# one compilation for every single via-point plan of this module (the goal is traced)
_solve_via_jit = jax.jit(_solve_via)


def test_vmap_over_cost_parameters_equals_loop_and_compiles_once():
    goals = jnp.array([-0.3, -0.2, 0.1])
    batched = jax.jit(jax.vmap(_solve_via))
    plans = batched(goals)
    for i, g in enumerate(goals):
        one = _solve_via_jit(g)
        np.testing.assert_allclose(
            np.asarray(plans.controller.offsets[i]), np.asarray(one.controller.offsets), rtol=2e-4, atol=1e-3
        )
        np.testing.assert_allclose(np.asarray(plans.states[i, 30, 0]), float(one.states[30, 0]), atol=1e-4)
    batched(goals + 0.05)
    assert batched._cache_size() == 1
    # one problem after another (lax.map) gives the lock-step batch's plans
    mapped = jax.jit(lambda g: aico.map_problems(_solve_via, g, "map"))(goals)
    np.testing.assert_array_equal(np.asarray(mapped.iterations), np.asarray(plans.iterations))
    np.testing.assert_allclose(
        np.asarray(mapped.controller.offsets), np.asarray(plans.controller.offsets), rtol=1e-5, atol=1e-5
    )
    with pytest.raises(ValueError, match="batching"):
        aico.map_problems(_solve_via, goals, "pmap")


def test_controller_policy_replays_the_plan():
    plan = _solve_via_jit(jnp.asarray(-0.2, jnp.float32))  # not weak-typed, as the vmap test's goals: one compilation
    x, xs = jnp.zeros(2), [jnp.zeros(2)]
    dyn, _ = _via_problem(-0.2)
    for t in range(T_VIA):
        x = dyn(x, aico.controller_policy(plan.controller, x, jnp.asarray(t), None))
        xs.append(x)
    np.testing.assert_allclose(np.stack(xs), np.asarray(plan.states), atol=1e-4)


def test_belief_is_tightest_at_the_via_point():
    """With Q → 0 the belief mean (forward × backward × task messages) is the plan itself."""
    dyn, cost = _via_problem(-0.2)
    params = aico.default_params(2, planning_noise=1e-8)
    plan = jax.jit(lambda p: aico.solve(aico.Config(belief=True), p, dyn, cost, *_via_start()))(params)
    var = np.asarray(plan.belief_cov[:, 0, 0])
    assert np.all(np.isfinite(var))
    assert var[30] < var[20] and var[30] < var[40]
    np.testing.assert_allclose(np.asarray(plan.belief_mean[:, 0]), np.asarray(plan.states[:, 0]), atol=2e-3)


def test_bad_input_raises():
    with pytest.raises(ValueError, match="max_iterations"):
        aico.Config(max_iterations=0)
    with pytest.raises(ValueError, match="rollout"):
        aico.Config(rollout="exact")
    with pytest.raises(ValueError, match="sweep"):
        aico.Config(sweep="fast")
    with pytest.raises(ValueError, match="loop"):
        aico.Config(loop="for")
    with pytest.raises(ValueError, match="damping"):
        aico.default_params(2, damping=0.0)
    with pytest.raises(ValueError, match="u_low"):
        aico.make_limits(2, 1, u_low=1.0, u_high=-1.0)
    dyn, cost = _via_problem(0.0)
    with pytest.raises(ValueError, match="states has shape"):
        aico.solve(aico.Config(), aico.default_params(2), dyn, cost, jnp.zeros(2), jnp.zeros((3, 2)), jnp.zeros((5, 1)))


def test_nonfinite_dynamics_keep_the_last_finite_iterate():
    def dyn(x, u):
        return jnp.where(jnp.abs(x[0]) > 0.5, jnp.nan, 1.0) * (x + jnp.stack([x[1], u[0]]) * DT)

    _, cost = _via_problem(-0.2)
    plan = jax.jit(lambda p: aico.solve(aico.Config(), p, dyn, cost, *_via_start()))(aico.default_params(2))
    assert bool(plan.nonfinite)
    assert np.all(np.isfinite(np.asarray(plan.states))) and np.all(np.isfinite(np.asarray(plan.controller.gains)))


def test_default_dtype_follows_x64():
    """default_params / make_limits default to JAX's default float; an explicit dtype wins."""
    for make in (lambda **kw: aico.default_params(2, **kw), lambda **kw: aico.make_limits(2, 1, **kw)):
        assert all(leaf.dtype == jnp.float32 for leaf in jax.tree_util.tree_leaves(make()))
        with float64():
            assert all(leaf.dtype == jnp.float64 for leaf in jax.tree_util.tree_leaves(make()))
            assert all(leaf.dtype == jnp.float32 for leaf in jax.tree_util.tree_leaves(make(dtype=jnp.float32)))

    # a float32 plan under x64: float64 params and a cost with float64 constants plan in x0's dtype
    with float64():
        dyn, cost = _via_problem(jnp.float64(0.3))
        x0, xs, us = (v.astype(jnp.float32) for v in _via_start())
        for factor in ("ordinary", "square-root"):
            plan = aico.solve(aico.Config(factor=factor), aico.default_params(2), dyn, cost, x0, xs, us)
            assert plan.states.dtype == jnp.float32 and plan.controller.offsets.dtype == jnp.float32
            assert np.isfinite(float(plan.cost))


# ---------------------------------------------------------------------------------------
# Parallel-in-time sweeps, the fixed-count loop, the nonlinear line search


def _sweeps_agree(A, B, a, R, r, H, h, q, x0):
    """max ‖·‖-relative difference of the parallel and sequential backward pass and rollout (jitted)."""
    seq = jax.jit(aico._backward)(A, B, a, R, r, H, h, q)
    par = jax.jit(aico._backward_parallel)(A, B, a, R, r, H, h, q)
    errors = {name: _rel(x, y) for name, x, y in zip(("o", "O", "V", "v"), par, seq, strict=True)}
    rolls = [
        jax.jit(f)(A, B, a, seq[0], seq[1], x0) for f in (aico._rollout_linearized, aico._rollout_linearized_parallel)
    ]
    errors.update(xs=_rel(rolls[1][0], rolls[0][0]), us=_rel(rolls[1][1], rolls[0][1]))
    return errors


def test_parallel_sweeps_equal_the_sequential_ones_on_the_4link_balancer():
    """One backward pass and one linearised rollout on the 4-link benchmark problem (T = 100,
    float64), at its straight-line start."""
    from benchmarks.aico import Problem

    with float64():
        prob = Problem(100, "float64")
        g1 = prob.via_states(1)[0]
        xs, us = prob.initial(g1)
        lin = jax.jit(
            lambda xs, us: (
                aico._linearize(prob.dynamics, xs, us) + aico._expand_cost(prob.cost(g1), xs, us, prob.limits)
            )
        )
        errors = _sweeps_agree(*lin(xs, us), jnp.zeros(8, jnp.float64), prob.x0)
    assert max(errors.values()) <= 1e-9, errors


def test_fixed_count_loop_equals_the_while_loop():
    goals = jnp.array([-0.3, 0.1])  # two problems in one batch: one converges first and is masked
    runs = {}
    for loop in ("while", "scan"):
        cfg = aico.Config(max_iterations=8, loop=loop)

        def one(goal, cfg=cfg):
            return aico.solve(cfg, aico.default_params(2), *_via_problem(goal), *_via_start())

        runs[loop] = jax.jit(jax.vmap(one))(goals)
    w, s = runs["while"], runs["scan"]
    np.testing.assert_array_equal(np.asarray(w.iterations), np.asarray(s.iterations))
    np.testing.assert_array_equal(np.asarray(w.controller.gains), np.asarray(s.controller.gains))
    np.testing.assert_array_equal(np.asarray(w.costs), np.asarray(s.costs))


def test_nonlinear_rollout_never_accepts_a_cost_increase(swing_up):
    """rollout="nonlinear" has a line search: the accepted costs never rise (beyond the tolerance)."""
    for eta in (1.0, 0.5):
        costs = np.asarray(swing_up["plans"][eta].costs)
        costs = costs[np.isfinite(costs)]
        assert np.all(np.diff(costs[1:]) <= 1e-9 * np.abs(costs[2:])), eta


def test_executed_rollout_reports_the_plan_on_the_dynamics(swing_up):
    """For the linearised rollout, executed_* is the controller replayed on F itself."""
    plan, dyn = swing_up["plans"]["linearized"], swing_up["dyn"]
    with float64():
        x, xs = swing_up["x0"], [swing_up["x0"]]
        for t in range(SWING_T):
            x = dyn(x, plan.controller(x, jnp.asarray(t)))
            xs.append(x)
    np.testing.assert_allclose(np.stack(xs), np.asarray(plan.executed_states), rtol=1e-9, atol=1e-12)
    nonlinear = swing_up["plans"][1.0]
    np.testing.assert_array_equal(np.asarray(nonlinear.executed_states), np.asarray(nonlinear.states))
    assert float(nonlinear.executed_cost) == float(nonlinear.cost)
