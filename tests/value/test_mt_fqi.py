"""Motion-template RL (mpjax.value.mt_fqi): SMDP-FQI over a template library with optimized LAWER."""

from __future__ import annotations

import dataclasses
import itertools
from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mpjax._struct import config_dataclass
from mpjax.primitives import motion_templates as mt
from mpjax.primitives import smdp
from mpjax.value import fqi, mt_fqi
from tasks import registry
from tests.conftest import float64

HORIZON = 40
TASK = registry.make("pendulum-swingup", horizon=HORIZON, c2=0.025)
LIB = mt.torque_templates()
CFG = mt_fqi.Config(capacity=32, n_fqi=2, n_opt=4, m_opt=2)
EC = smdp.ExecutorConfig(max_segments=8)
# [θ, θ̇, u_t]: m2/m4 read u_t (thesis §7.8.1)
METRIC = [[30, 3, 0], [30, 3, 0], [30, 3, 1], [30, 3, 0], [30, 3, 1], [30, 3, 0]]
MEAN = [[4.0, 2.0, 0.5], [4.0, 2.0, 0.5], [2.0, 0.5], [4.0, 2.0, 0.5], [2.0, 0.5], [20.0, 5.0]]
STD = [[1.0, 1.0, 0.2], [1.0, 1.0, 0.2], [1.0, 0.2], [1.0, 1.0, 0.2], [1.0, 0.2], [5.0, 2.0]]
LOW = [[0, 0.1, 0.05], [0, 0.1, 0.05], [0.1, 0.05], [0, 0.1, 0.05], [0.1, 0.05], [0, 0]]
HIGH = [[5, 6, 2], [5, 6, 2], [6, 2], [5, 6, 2], [6, 2], [60, 20]]


def params(**kw):
    return mt_fqi.default_params(LIB, METRIC, MEAN, STD, LOW, HIGH, temperature=5.0, **kw)


# ---------------------------------------------------------------------------------------------
# Optimized LAWER (Eqs. 7.6-7.9)


def _problem(n=40, seed=0, dtype=jnp.float32):
    rng = np.random.default_rng(seed)
    x = jnp.asarray(rng.normal(size=(n, 2)), dtype)
    valid = jnp.asarray(np.arange(n) < n - 4)  # four empty rows
    q = jnp.asarray(-np.abs(rng.normal(3.0, 1.0, size=n)), dtype) * valid
    kern = mt_fqi.template_kernel(CFG, x, valid, None)
    return kern, q, valid


def test_value_far_from_the_data_is_bounded_by_the_nearest_sample():
    kern, q, valid = _problem()
    far = jnp.asarray([[40.0, 0.0]])  # every weight underflows
    nearest = int(
        np.argmin(np.where(np.asarray(valid), np.sum((np.asarray(kern.x) - np.asarray(far)) ** 2, 1), np.inf))
    )
    v = mt_fqi.value_at(CFG, kern, far, q, jnp.ones_like(q), 1e-3)
    assert float(v[0]) <= float(q[nearest]) + 1e-6


def test_step_rule_moves_the_largest_weight_by_exactly_the_step_and_stays_in_the_box():
    kern, q, valid = _problem()
    v = jnp.full(q.shape, -3.0) * valid
    u0 = jnp.full((q.shape[0], 2), 0.5) * valid[:, None]
    etas = jnp.asarray([1.0, 20.0])
    u1 = mt_fqi.ascent_steps(CFG, kern, q, v, u0, etas, 0.025, 1)
    change = np.abs(np.asarray(u1 - u0))
    np.testing.assert_allclose(change.max(axis=0), [0.01, 0.01], rtol=1e-5)
    assert np.all(change[~np.asarray(valid)] == 0)
    u = mt_fqi.ascent_steps(CFG, kern, q, v, u0, etas, 0.025, 300)
    assert float(u.min()) >= 0.0 and float(u.max()) <= 1.0
    assert np.all(np.asarray(u)[~np.asarray(valid)] == 0)


def test_objective_increases_and_autodiff_gradient_equals_eq_7_9():
    with float64():
        kern, q, valid = _problem(dtype=jnp.float64)
        w = kern.dense
        v = jnp.full(q.shape, -3.0, jnp.float64) * valid
        u0 = jnp.full((q.shape[0], 1), 0.3, jnp.float64) * valid[:, None]
        auto = jax.grad(mt_fqi.objective, argnums=3)(w, q, v, u0[:, 0], 0.025, 1.0, valid)
        closed = mt_fqi.objective_gradient(w, q, v, u0[:, 0], 0.025, 1.0, valid)
        np.testing.assert_allclose(np.asarray(auto) * np.asarray(valid), closed, rtol=1e-10, atol=1e-12)
        etas = jnp.asarray([1.0])
        c = [float(mt_fqi.objective(w, q, v, u0[:, 0], 0.025, 1.0, valid))]
        u = u0
        for _ in range(5):
            u = mt_fqi.ascent_steps(CFG, kern, q, v, u, etas, 0.025, 10)
            c.append(float(mt_fqi.objective(w, q, v, u[:, 0], 0.025, 1.0, valid)))
        assert all(b > a for a, b in itertools.pairwise(c)), c
        # the activation moves towards the constraint Σ_j w_ij u_j = η (Eq. 7.7)
        err0 = float(mt_fqi.activation_error(CFG, kern, u0[:, 0], 1.0))
        assert float(mt_fqi.activation_error(CFG, kern, u[:, 0], 1.0)) < err0


# ---------------------------------------------------------------------------------------------
# SMDP-FQI with one constant, one-step template = flat FQI


@config_dataclass
class ConstantTemplate:
    """u = w[0] for w[1] seconds."""

    name: str = "c"
    n_joints: int = 1
    n_params: ClassVar[int] = 2
    terminal: ClassVar[bool] = False
    reads_state: ClassVar[bool] = False

    def duration(self, w):
        return w[1]

    def action(self, w, t, obs, start_obs, start_action):
        return w[:1]


def test_one_constant_unit_template_is_flat_fqi():
    dt = TASK.spec.dt
    lib = mt.TemplateLibrary(templates=(ConstantTemplate(),), allowed=((True,), (True,)))
    cfg = mt_fqi.Config(capacity=64, n_fqi=3, n_opt=4, m_opt=2)
    par = mt_fqi.default_params(lib, [[30, 3, 0]], [[0.0, dt]], [[2.0, 0.0]], [[-5, 0.5 * dt]], [[5, 1.5 * dt]])
    key = jax.random.PRNGKey(1)
    eps = mt_fqi.collect(
        key,
        TASK,
        lib,
        cfg,
        par,
        mt_fqi.empty_model(cfg, par, mt_fqi.empty_buffers(lib, 64, 3)),
        3,
        executor_config=smdp.ExecutorConfig(max_segments=16, horizon=16),
    )
    data, counts = mt_fqi.add_episodes(mt_fqi.empty_buffers(lib, 64, 3), lib, eps)
    assert int(counts["n_added"][0]) == 48  # 3 episodes of 16 one-step templates
    np.testing.assert_allclose(data.duration[0][data.valid[0]], dt, rtol=1e-6)
    model = mt_fqi.fit(cfg, par, lib, data)
    # flat FQI (thesis Eq. 7.3) with γ = exp(−β Δt) on the same transitions, same regressor
    flat = jax.tree.map(lambda x: x[0], data)
    flat = dataclasses.replace(flat, duration=jnp.ones_like(flat.duration))
    gamma = jnp.exp(-par.beta * dt)
    metric, centre = par.state_metric[0], jnp.sum(flat.s * flat.valid[:, None], 0) / jnp.sum(flat.valid)
    kern = mt_fqi.template_kernel(cfg, (flat.s - centre[None]) * jnp.sqrt(metric)[None], flat.valid, None)
    xn = (flat.s_next - centre[None]) * jnp.sqrt(metric)[None]
    q, u, u_exp = jnp.zeros(64), jnp.zeros(64), jnp.zeros(64)
    rho = kern.dense @ flat.valid.astype(jnp.float32)
    for k in range(cfg.n_fqi):
        v_next = mt_fqi.value_at(cfg, kern, xn, q, u, par.ridge)  # max over A = {the template}
        q = fqi.targets(flat, v_next, fqi.discount_factors(flat, gamma=gamma))
        first = jnp.clip(jnp.stack([1 / rho, par.eta_exp / rho], 1), 0, 1) * flat.valid[:, None]
        u0 = first if k == 0 else jnp.stack([u, u_exp], 1)
        uu, _ = mt_fqi.optimize_weights(cfg, kern, q, u0, par.lam, par.eta_exp, par.ridge)
        u, u_exp = uu[:, 0], uu[:, 1]
    # float32, two programs over 3 FQI iterations of weight optimisation (whose step rule
    # amplifies rounding, benchmarks/mt_fqi.py): Q 5e-5 relative and u 8e-5 absolute seen with
    # the suite's loop emitters (tests/conftest.py)
    np.testing.assert_allclose(model.q[0], q, rtol=1e-4, atol=2e-4)
    np.testing.assert_allclose(model.u[0], u, rtol=2e-4, atol=2e-4)  # 8e-5 seen there, u ≤ 0.5


# ---------------------------------------------------------------------------------------------
# Data: the executor through the rollout engine, masking of bad segments


def test_buffers_hold_the_executor_records_of_a_fixed_schedule():
    sched = smdp.make_schedule(
        LIB, [("m0", [4.0, 2.0, 0.4]), ("m3", [4.0, 1.0, 0.3]), ("m4", [1.0, 0.3]), ("m5", [20.0, 5.0])]
    )
    key = jax.random.PRNGKey(3)
    ep = smdp.run_episode(key, TASK, LIB, smdp.fixed_schedule, sched, beta=0.2, config=EC)
    batched = jax.tree.map(lambda x: x[None], ep)
    data, counts = mt_fqi.add_episodes(mt_fqi.empty_buffers(LIB, 8, 3), LIB, batched)
    seg = ep.segments
    for k in range(int(ep.n_segments)):
        p = int(seg.template[k])
        row = int(np.flatnonzero(np.asarray(data.valid[p]))[0])
        np.testing.assert_allclose(data.s[p, row], np.concatenate([seg.start_obs[k], seg.start_action[k]]))
        np.testing.assert_allclose(data.s_next[p, row], np.concatenate([seg.next_obs[k], seg.next_action[k]]))
        np.testing.assert_allclose(data.a[p, row], seg.params[k])
        np.testing.assert_allclose(data.r[p, row], seg.discounted_reward[k])
        np.testing.assert_allclose(data.duration[p, row], seg.duration[k])
        assert bool(data.terminal[p, row]) == (bool(seg.done[k]) and LIB.templates[p].terminal)
    np.testing.assert_array_equal(counts["n_added"], [1, 0, 0, 1, 1, 1])


def test_nonfinite_and_cut_segments_never_enter_the_buffers():
    good = smdp.make_schedule(LIB, [("m0", [4.0, 2.0, 0.4]), ("m3", [4.0, 1.0, 5.0])])  # m3 cut by the horizon
    bad = smdp.make_schedule(LIB, [("m0", [jnp.nan, 2.0, 0.4]), ("m5", [20.0, 5.0])])
    keys = jax.random.split(jax.random.PRNGKey(0), 2)
    eps = [
        smdp.run_episode(k, TASK, LIB, smdp.fixed_schedule, s, config=EC)
        for k, s in zip(keys, (good, bad), strict=True)
    ]
    batched = jax.tree.map(lambda *x: jnp.stack(x), *eps)
    data, counts = mt_fqi.add_episodes(mt_fqi.empty_buffers(LIB, 8, 3), LIB, batched)
    assert int(counts["n_nonfinite"]) >= 1 and int(counts["n_truncated"]) == 1
    np.testing.assert_array_equal(counts["n_added"], [1, 0, 0, 0, 0, 0])
    for leaf in (data.s, data.a, data.r, data.s_next):
        assert np.all(np.isfinite(np.asarray(leaf)))


# ---------------------------------------------------------------------------------------------
# Learning cycles: one compilation across fill levels, vmap over trials = a loop


def test_cycles_compile_once_and_batched_trials_equal_single_ones():
    par = params()
    keys = jax.random.split(jax.random.PRNGKey(0), 2)
    learners = jax.tree.map(lambda x: jnp.stack([x, x]), mt_fqi.init_learner(CFG, par, LIB, TASK))
    singles = [mt_fqi.init_learner(CFG, par, LIB, TASK) for _ in range(2)]
    for c in range(2):
        ck = jax.vmap(lambda k: jax.random.fold_in(k, c))(keys)
        learners, metrics = mt_fqi.cycle_batch(ck, TASK, LIB, CFG, par, learners, 4, executor_config=EC)
        outs = [mt_fqi.cycle(ck[b], TASK, LIB, CFG, par, singles[b], 4, executor_config=EC) for b in range(2)]
        singles = [o[0] for o in outs]
        # B = 2 and B = 1 are different float32 programs: their rounding differs, and the step rule
        # (divide by max |∂C/∂u|) carries it on; the same data, the same decisions
        for b in range(2):
            np.testing.assert_allclose(metrics["greedy_return"][b], outs[b][1]["greedy_return"], rtol=1e-3)
            np.testing.assert_array_equal(learners.data.valid[b], singles[b].data.valid)
            np.testing.assert_allclose(learners.model.q[b], singles[b].model.q, rtol=1e-2, atol=1e-2)
    assert int(np.sum(metrics["n_data"][0])) > 4
    assert mt_fqi._cycles_gauss_batch._cache_size() == 2  # B = 2 and B = 1, each compiled once over 2 fill levels
    m = singles[0].model
    v = mt_fqi.values(CFG, par, m, jnp.zeros(3))
    mean, chol = mt_fqi.policy(CFG, par, m, jnp.zeros(3))
    assert v.shape == (6,) and mean.shape == (6, 3) and chol.shape == (6, 3, 3)
    assert np.all(np.isfinite(np.asarray(v))) and np.all(np.asarray(mean) * (1 - np.asarray(par.mask)) == 0)


def test_tree_fit_with_the_stored_leaf_kernel_equals_segment_sums_and_threads_change_nothing():
    from benchmarks import mt_fqi as bench

    lib, par = bench.library(), bench.swingup_params(jnp.float32)
    data = bench.synthetic_data(24, par, seed=3)
    # one FQI iteration: the storage forms' products then agree to rounding; a second iteration's
    # template optimisation (the step divides by max |∂C/∂u|) amplifies that rounding chaotically
    # (seen on an AMD EPYC host: v 0.41 apart at 5 of 144 entries, float64 as float32)
    cfg = mt_fqi.Config(capacity=24, n_fqi=1, n_opt=6, m_opt=3, kernel="tree", n_trees=4, n_min=3)
    dense = mt_fqi.fit(cfg, par, lib, data, seed=1)  # capacity ≤ tree_dense_max: the (N, N) leaf kernel
    sums = mt_fqi.fit(dataclasses.replace(cfg, tree_dense_max=16), par, lib, data, seed=1)  # per-tree sums
    scale = float(np.max(np.abs(np.asarray(dense.q))))
    for name in ("q", "v", "u", "u_exp"):
        tol = 1e-4 * (scale if name in ("q", "v") else 1.0)  # targets and values scale with Q̃; u ∈ [0, 1]
        np.testing.assert_allclose(getattr(sums, name), getattr(dense, name), atol=tol, err_msg=name)
    # the refits of 3 templates side by side (host threads) give the same forests as one by one
    one = mt_fqi._refit_forests(cfg, par, dense, dense.v, seed=5)
    threaded = mt_fqi._refit_forests(dataclasses.replace(cfg, refit_threads=3), par, dense, dense.v, seed=5)
    for a, b in zip(jax.tree.leaves(one), jax.tree.leaves(threaded), strict=True):
        np.testing.assert_array_equal(a, b)


# ---------------------------------------------------------------------------------------------
# Validation


def test_bad_input_raises():
    with pytest.raises(ValueError, match="eta_exp"):
        params(eta_exp=0.0)
    with pytest.raises(ValueError, match="n_min"):
        mt_fqi.Config(n_min=0)
    with pytest.raises(ValueError, match="m_opt"):
        mt_fqi.Config(n_opt=10, m_opt=3)
    with pytest.raises(ValueError, match="kernel"):
        mt_fqi.Config(kernel="rbf")
    with pytest.raises(ValueError, match="n_trees"):
        mt_fqi.Config(kernel="tree", n_trees=1000)  # one shared leaf would weigh less than the bound's threshold
    with pytest.raises(ValueError, match="name"):
        LIB.index("m9")  # unknown template
    with pytest.raises(ValueError, match="one per template"):
        mt_fqi.default_params(LIB, METRIC, MEAN[:5], STD, LOW, HIGH)
    empty_after = mt.TemplateLibrary(templates=(ConstantTemplate(),), allowed=((True,), (False,)))
    with pytest.raises(ValueError, match="allowed set after"):
        mt_fqi.default_params(empty_after, [[1, 1, 0]], [[0, 0.05]], [[1, 0]], [[-1, 0]], [[1, 1]])
    empty_start = mt.TemplateLibrary(templates=(ConstantTemplate(),), allowed=((False,), (True,)))
    with pytest.raises(ValueError, match="first decision"):
        mt_fqi.default_params(empty_start, [[1, 1, 0]], [[0, 0.05]], [[1, 0]], [[-1, 0]], [[1, 1]])
    with pytest.raises(ValueError, match="capacity"):
        mt_fqi.fit(CFG, params(), LIB, mt_fqi.empty_buffers(LIB, 16, 3))
