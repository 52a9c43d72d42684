"""The SMDP executor of motion templates (mpjax.primitives.smdp): a stateful policy of the rollout engine."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mpjax import rollout as ro
from mpjax.primitives import motion_templates as mt
from mpjax.primitives import smdp
from mpjax.types import EpisodeEnd
from tasks import registry
from tests.primitives.test_motion_templates import BALANCE_M1, BALANCE_M2

PENDULUM_HORIZON = 60
BALANCE_HORIZON = 80
CONFIG = smdp.ExecutorConfig(max_segments=8, record="full")
BALANCE_CONFIG = smdp.ExecutorConfig(max_segments=3, record="full")
BETA = 0.2


# ---------------------------------------------------------------------------------------
# A plain Python-loop execution of a template schedule (the reference)


_JITTED: dict = {}


def python_loop(task, library, schedule, key, beta, horizon):
    # jitted pieces, called one step at a time from Python (eager dispatch would be slow)
    key_ = (id(task), library)
    if key_ not in _JITTED:
        _JITTED[key_] = (task, jax.jit(task.step), [jax.jit(tpl.action) for tpl in library.templates])
    _, step, actions = _JITTED[key_]
    reset_key, run_key = jax.random.split(key)
    state = task.reset(reset_key)
    last_valid, dt = state, task.spec.dt
    last_action = jnp.zeros((task.spec.action_dim,), task.action_low.dtype)
    segments, t, done, terminated, total = [], 0, False, False, 0.0
    for k in range(schedule.templates.shape[0]):
        if done or t >= horizon:
            break
        p = int(schedule.templates[k])
        tpl = library.templates[p]
        w = schedule.params[k][: tpl.n_params]
        d = float(tpl.duration(w))
        n = horizon if math.isinf(d) else max(1, min(horizon, round(d / dt)))
        start_obs, start_action = task.observe(state), last_action
        seg = dict(template=p, start_obs=np.asarray(start_obs), start_action=np.asarray(start_action), start_step=t)
        reward = discounted = 0.0
        j, term = 0, False
        while j < n and t < horizon:
            _, env_key = jax.random.split(jax.random.fold_in(run_key, t))
            a = actions[p](w, j * dt, task.observe(state), start_obs, start_action)
            a = jnp.clip(a, task.action_low, task.action_high)
            nxt, r, term = step(env_key, state, a)
            term = bool(term)
            reward += float(r)
            discounted += math.exp(-beta * j * dt) * float(r)
            last_valid = state if term else nxt
            state, last_action = nxt, a
            j, t = j + 1, t + 1
            if term:
                done = terminated = True
                break
        if tpl.terminal and j == n:
            done = True
        total += reward
        seg.update(
            steps=j,
            reward=reward,
            discounted=discounted,
            next_obs=np.asarray(task.observe(state)),
            next_action=np.asarray(last_action),
            next_x=np.asarray(state.x),
            terminated=term,
            truncated=j < n and not term,
            done=done or t >= horizon,
        )
        segments.append(seg)
    end = EpisodeEnd(
        final_state=state, last_valid_state=last_valid, length=jnp.int32(t), terminated=jnp.asarray(terminated)
    )
    terminal = float(task.terminal_reward(end))
    segments[-1]["reward"] += terminal
    segments[-1]["discounted"] += math.exp(-beta * segments[-1]["steps"] * dt) * terminal
    segments[-1]["done"] = True
    return segments, total + terminal, t


def assert_matches_reference(ep, segments, total, length, dt, atol):
    s = ep.segments
    n = len(segments)
    assert int(ep.n_segments) == n
    assert int(ep.trajectory.length) == length
    np.testing.assert_array_equal(np.asarray(s.valid), np.arange(s.valid.shape[0]) < n)
    np.testing.assert_array_equal(s.template[:n], [g["template"] for g in segments])
    np.testing.assert_array_equal(s.start_step[:n], [g["start_step"] for g in segments])
    np.testing.assert_array_equal(s.duration_steps[:n], [g["steps"] for g in segments])
    np.testing.assert_allclose(s.duration[:n], [g["steps"] * dt for g in segments], rtol=1e-6)
    np.testing.assert_allclose(s.reward[:n], [g["reward"] for g in segments], rtol=1e-4, atol=atol)
    np.testing.assert_allclose(s.discounted_reward[:n], [g["discounted"] for g in segments], rtol=1e-4, atol=atol)
    for name, ref in [("start_obs", "start_obs"), ("start_action", "start_action"), ("next_obs", "next_obs")]:
        np.testing.assert_allclose(getattr(s, name)[:n], np.stack([g[ref] for g in segments]), rtol=1e-4, atol=1e-3)
    np.testing.assert_allclose(s.next_action[:n], np.stack([g["next_action"] for g in segments]), rtol=1e-4, atol=1e-3)
    np.testing.assert_allclose(s.next_state.x[:n], np.stack([g["next_x"] for g in segments]), rtol=1e-4, atol=1e-3)
    for flag in ("done", "terminated", "truncated"):
        np.testing.assert_array_equal(getattr(s, flag)[:n], [g[flag] for g in segments], err_msg=flag)
    assert float(ep.trajectory.episode_return) == pytest.approx(total, rel=1e-4)
    # the segments' rewards (terminal reward in the last) sum to the episode return
    assert float(s.reward.sum()) == pytest.approx(float(ep.trajectory.episode_return), rel=1e-5)


# ---------------------------------------------------------------------------------------
# Shared episodes (few compilations)


@pytest.fixture(scope="module")
def pendulum():
    task = registry.make("pendulum-swingup", horizon=PENDULUM_HORIZON)
    lib = mt.torque_templates()
    steps = [
        ("m0", [2.0, 4.0, 0.4]),
        ("m3", [4.0, 1.0, 0.5]),
        ("m4", [3.0, 0.35]),
        ("m1", [5.0, 1.0, 0.62]),
        ("m2", [3.0, 0.3]),
        ("m5", [20.0, 5.0]),
    ]
    schedule = smdp.make_schedule(lib, steps + [("m5", [0.0, 0.0])] * 2)
    ep = smdp.run_episode(jax.random.PRNGKey(0), task, lib, smdp.fixed_schedule, schedule, beta=BETA, config=CONFIG)
    return task, lib, schedule, ep


@pytest.fixture(scope="module")
def balance():
    task = registry.make("balance-2link", horizon=BALANCE_HORIZON)
    lib = mt.velocity_templates()
    schedule = smdp.make_schedule(lib, [("m1", BALANCE_M1), ("m2", BALANCE_M2), ("m2", BALANCE_M2)])
    return task, lib, schedule


# ---------------------------------------------------------------------------------------
# The SMDP executor


def test_executor_matches_python_loop_torque_templates(pendulum):
    task, lib, schedule, ep = pendulum
    segments, total, length = python_loop(task, lib, schedule, jax.random.PRNGKey(0), BETA, PENDULUM_HORIZON)
    assert [g["template"] for g in segments] == [0, 3, 4, 1, 2, 5]
    assert_matches_reference(ep, segments, total, length, task.spec.dt, atol=1e-3)
    s = ep.segments
    assert bool(s.truncated[5]) and bool(s.done[5])  # m5 (20 s) cut at the horizon
    assert not bool(ep.segments_exhausted) and not bool(ep.invalid_choice) and not bool(ep.trajectory.nonfinite)
    np.testing.assert_array_equal(s.allowed[:6], True)
    # torque continuity at the rise → fall switches (m3 → m4, m1 → m2): a2 := u_t
    actions, tpl = np.asarray(ep.trajectory.actions[:, 0]), np.asarray(ep.trajectory.extras["template"])
    for start in np.asarray(s.start_step)[[2, 4]]:
        assert actions[start] == pytest.approx(actions[start - 1], rel=1e-6)
        assert abs(actions[start - 1]) > 3.0
    np.testing.assert_array_equal(tpl, np.repeat([0, 3, 4, 1, 2, 5], np.asarray(s.duration_steps[:6])))
    # the extended state of m2/m4: u_t is the previous segment's last torque
    np.testing.assert_allclose(s.start_action[1:6], s.next_action[:5], rtol=1e-6)
    np.testing.assert_allclose(s.start_obs[1:6], s.next_obs[:5], rtol=1e-6)


def falling_schedule(lib):
    """m1 towards a hip set-point beyond the hip's valid range (1.6 rad): the robot falls."""
    m1 = BALANCE_M1.replace(p1=jnp.array([0.2, 2.5]))
    return smdp.make_schedule(lib, [("m1", m1), ("m2", BALANCE_M2), ("m2", BALANCE_M2)])


def test_executor_matches_python_loop_velocity_templates(balance):
    task, lib, schedule = balance
    for seed, sched, order in [(1, schedule, [0, 1]), (2, falling_schedule(lib), [0])]:
        key = jax.random.PRNGKey(seed)
        ep = smdp.run_episode(key, task, lib, smdp.fixed_schedule, sched, beta=BETA, config=BALANCE_CONFIG)
        segments, total, length = python_loop(task, lib, sched, key, BETA, BALANCE_HORIZON)
        assert [g["template"] for g in segments] == order  # m2 runs until the episode ends
        assert_matches_reference(ep, segments, total, length, task.spec.dt, atol=1e-2)
        if len(order) == 2:
            # m1 ran d1 + d2 = 0.35 s; the start state of m2 (q(0), v(0)) is where m1 ended
            assert int(ep.segments.duration_steps[0]) == 35
            np.testing.assert_allclose(ep.segments.start_obs[1], ep.segments.next_obs[0])
            assert bool(ep.segments.truncated[1]) and not bool(ep.trajectory.terminated)
        else:  # the fall ends m1 early; its terminal reward −2000 (T_f − 5)² is in the last segment
            assert bool(ep.segments.terminated[0]) and bool(ep.trajectory.terminated)
            assert int(ep.segments.duration_steps[0]) < 35 and float(ep.trajectory.terminal_reward) < 0


def test_vmap_over_episodes_equals_per_episode(balance):
    task, lib, schedule = balance
    keys = jax.random.split(jax.random.PRNGKey(7), 3)
    batch = smdp.run_episodes(keys, task, lib, smdp.fixed_schedule, schedule, beta=BETA, config=BALANCE_CONFIG)
    assert batch.segments.reward.shape == (3, 3)
    assert batch.trajectory.actions.shape == (3, BALANCE_HORIZON, 2)
    schedules = [schedule, falling_schedule(lib), schedule]
    stacked = jax.tree.map(lambda *x: jnp.stack(x), *schedules)
    per_params = smdp.run_episodes(
        keys, task, lib, smdp.fixed_schedule, stacked, beta=BETA, params_batched=True, config=BALANCE_CONFIG
    )
    for i in range(3):
        for out, sched in [(batch, schedule), (per_params, schedules[i])]:
            one = smdp.run_episode(keys[i], task, lib, smdp.fixed_schedule, sched, beta=BETA, config=BALANCE_CONFIG)
            for got, want in zip(jax.tree.leaves(out), jax.tree.leaves(one), strict=True):
                np.testing.assert_allclose(np.asarray(got[i], float), np.asarray(want, float), rtol=2e-5, atol=1e-4)
    assert bool(per_params.trajectory.terminated[1]) and not bool(batch.trajectory.terminated[1])
    # segment rewards sum to the episode returns, episode by episode
    for out in (batch, per_params):
        np.testing.assert_allclose(out.segments.reward.sum(1), out.trajectory.episode_return, rtol=1e-5)


def test_jit_compiles_once(pendulum):
    task, lib, schedule, _ = pendulum
    size = smdp._run_one._cache_size()
    other = smdp.Schedule(templates=schedule.templates, params=schedule.params * 0.9)
    smdp.run_episode(jax.random.PRNGKey(3), task, lib, smdp.fixed_schedule, other, beta=0.5, config=CONFIG)
    task2 = registry.make("pendulum-swingup", horizon=PENDULUM_HORIZON, c2=0.075)
    smdp.run_episode(jax.random.PRNGKey(4), task2, lib, smdp.fixed_schedule, schedule, beta=0.1, config=CONFIG)
    assert smdp._run_one._cache_size() == size


def test_the_executor_is_a_rollout_policy(pendulum):
    """run_episode is the engine's rollout of the executor policy, then episode()."""
    task, lib, schedule, ep = pendulum
    policy = smdp.executor(task, lib, smdp.fixed_schedule, CONFIG)
    assert ro.is_stateful(policy) and ro.has_observe(policy) and ro.has_stop(policy)
    beta = jnp.float32(BETA)
    traj = ro.rollout(jax.random.PRNGKey(0), task, policy, smdp.SMDPParams(schedule, beta), horizon=policy.horizon)
    assert isinstance(traj.policy_state, smdp.ExecutorState)
    got = smdp.episode(traj, beta)
    assert got.trajectory.policy_state is None
    for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(ep), strict=True):
        np.testing.assert_allclose(np.asarray(a, float), np.asarray(b, float), rtol=1e-6, atol=1e-6)


def test_nonfinite_parameters_do_not_poison(pendulum):
    task, lib, schedule, _ = pendulum
    bad = smdp.Schedule(templates=schedule.templates, params=schedule.params.at[1, 0].set(jnp.nan))
    ep = smdp.run_episode(jax.random.PRNGKey(0), task, lib, smdp.fixed_schedule, bad, beta=BETA, config=CONFIG)
    assert bool(ep.trajectory.nonfinite) and float(ep.trajectory.episode_return) == -np.inf
    assert int(ep.n_segments) == 2 and bool(ep.segments.done[1]) and bool(ep.segments.truncated[1])
    assert int(ep.trajectory.length) == int(ep.segments.start_step[1]) + 1
    for leaf in jax.tree.leaves(ep.segments.replace(params=jnp.zeros(()))):
        assert np.all(np.isfinite(np.asarray(leaf, float))), leaf
    assert np.all(np.isfinite(ep.trajectory.observations))


def test_segments_exhausted_and_invalid_choice(pendulum):
    task, lib, _, _ = pendulum
    short = smdp.make_schedule(lib, [("m0", [1.0, 2.0, 0.1])] * 8)  # 8 × 2 steps; m0 after m0 is not allowed
    ep = smdp.run_episode(jax.random.PRNGKey(0), task, lib, smdp.fixed_schedule, short, beta=BETA, config=CONFIG)
    assert bool(ep.segments_exhausted) and bool(ep.invalid_choice)
    assert int(ep.n_segments) == 8 and int(ep.trajectory.length) == 16
    np.testing.assert_array_equal(ep.segments.allowed, [True] + [False] * 7)
    np.testing.assert_array_equal(ep.segments.done, [False] * 7 + [True])
    assert float(ep.segments.reward.sum()) == pytest.approx(float(ep.trajectory.episode_return), rel=1e-5)


def test_terminal_template_ends_episode():
    task = registry.make("pendulum-swingup", horizon=20)
    lib = mt.torque_templates(mt.TorqueTemplateConfig(balance_duration=0.3))
    sched = smdp.make_schedule(lib, [("m0", [1.0, 3.0, 0.2]), ("m5", [10.0, 2.0]), ("m0", [1.0, 3.0, 0.2])])
    config = smdp.ExecutorConfig(max_segments=3)
    ep = smdp.run_episode(jax.random.PRNGKey(0), task, lib, smdp.fixed_schedule, sched, config=config)
    assert int(ep.n_segments) == 2 and int(ep.trajectory.length) == 4 + 6
    assert bool(ep.segments.done[1]) and not bool(ep.segments.truncated[1]) and not bool(ep.segments.terminated[1])
    assert ep.trajectory.actions is None and not bool(ep.segments_exhausted)
    # discounting inside a segment: Σ_j e^{−β j Δt} r_j with β = 0 equals the plain sum
    ep0 = smdp.run_episode(jax.random.PRNGKey(0), task, lib, smdp.fixed_schedule, sched, beta=0.0, config=config)
    np.testing.assert_allclose(ep0.segments.discounted_reward, ep0.segments.reward, rtol=1e-6)
    assert np.all(np.asarray(ep.segments.discounted_reward[:2]) > np.asarray(ep.segments.reward[:2]))  # r < 0


def bad_shape_choice(params, key, decision):
    return jnp.int32(0), jnp.zeros(2)


def test_value_errors(pendulum):
    task, lib, schedule, _ = pendulum
    key = jax.random.PRNGKey(0)
    with pytest.raises(ValueError, match=r"params vector must have shape \(3,\)"):
        smdp.run_episode(key, task, lib, bad_shape_choice, None, config=smdp.ExecutorConfig(max_segments=2))
    with pytest.raises(ValueError, match="n_joints=2 must equal the action size 1"):
        smdp.run_episode(key, task, mt.velocity_templates(), smdp.fixed_schedule, schedule)
    with pytest.raises(ValueError, match="max_segments=0"):
        smdp.run_episode(key, task, lib, smdp.fixed_schedule, schedule, config=smdp.ExecutorConfig(max_segments=0))
    with pytest.raises(ValueError, match="record='all'"):
        smdp.run_episode(key, task, lib, smdp.fixed_schedule, schedule, config=smdp.ExecutorConfig(record="all"))
    with pytest.raises(ValueError, match="leading axis of size B=2"):
        smdp.run_episodes(jax.random.split(key, 2), task, lib, smdp.fixed_schedule, schedule, params_batched=True)


def test_push_recovery_episode(balance):
    """Ch. 7 §7.8.3, the ankle-hip strategy: m1 (set-point, 0.25 s) then m0 (hold) until the end."""
    task, _, _ = balance
    lib = mt.push_recovery_templates()
    k1, k2 = jnp.array([[300.0, 0.0], [0.0, 800.0]]), jnp.array([[40.0, 0.0], [0.0, 80.0]])
    m1 = mt.SetPointParams(k1=k1, k2=k2, p=jnp.array([0.1, 0.6]), d=jnp.float32(0.25))
    hold = mt.GainParams(k1=k1, k2=k2)
    sched = smdp.make_schedule(lib, [("m1", m1), ("m0", hold), ("m0", hold)])
    ep = smdp.run_episode(
        jax.random.PRNGKey(0), task, lib, smdp.fixed_schedule, sched, beta=BETA, config=BALANCE_CONFIG
    )
    seg = ep.segments
    assert int(seg.template[0]) == 1 and int(seg.duration_steps[0]) == round(0.25 / task.spec.dt)
    assert int(seg.template[1]) == 0 and bool(seg.done[int(ep.n_segments) - 1])
    np.testing.assert_allclose(
        jnp.sum(jnp.where(seg.valid, seg.reward, 0.0)), ep.trajectory.episode_return, rtol=1e-5, atol=1e-3
    )
