import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mpjax import policies
from mpjax import rollout as ro
from tasks import registry


def noisy_linear(params, obs, t, key):
    """a = K o + k + ε, recording ε (what step-based policy search consumes)."""
    gain, offset, scale = params
    eps = scale * jax.random.normal(key, offset.shape, offset.dtype)
    return gain @ obs + offset + eps, {"noise": eps}


def nan_at_three(params, obs, t, key):
    return jnp.where(t == 3, jnp.nan, 0.1) * jnp.ones_like(params)


def python_loop_rollout(task, policy, params, key):
    """The engine's semantics written as a plain Python loop (the reference)."""
    reset_key, run_key = jax.random.split(key)
    state = task.reset(reset_key)
    done, total, length, states, rewards, actions = False, 0.0, 0, [], [], []
    last_valid = state
    for t in range(task.spec.horizon):
        policy_key, env_key = jax.random.split(jax.random.fold_in(run_key, t))
        out = policy(params, task.observe(state), jnp.int32(t), policy_key)
        action = out[0] if isinstance(out, tuple) else out
        action = jnp.clip(action, task.action_low, task.action_high)
        states.append(state.x)
        actions.append(action)
        if done:
            rewards.append(0.0)
            continue
        nxt, reward, terminated = task.step(env_key, state, action)
        length += 1
        total += float(reward)
        rewards.append(float(reward))
        if bool(terminated):
            done = True
            last_valid = state
        else:
            last_valid = nxt
        state = nxt
    from mpjax.types import EpisodeEnd

    end = EpisodeEnd(
        final_state=state, last_valid_state=last_valid, length=jnp.int32(length), terminated=jnp.asarray(done)
    )
    total += float(task.terminal_reward(end))
    return np.stack(states), np.stack(actions), np.asarray(rewards), total, length


def linear_params(task, scale=0.3):
    a, o = task.spec.action_dim, task.spec.obs_dim
    gain = -0.5 * jnp.ones((a, o), task.action_low.dtype)
    return gain, jnp.zeros((a,), task.action_low.dtype), jnp.asarray(scale, task.action_low.dtype)


@pytest.mark.parametrize("name", ["pendulum-swingup", "via-point", "balance-2link"])
def test_scan_equals_python_loop(name):
    task = registry.make(name, horizon=40)
    params = linear_params(task)
    traj = ro.rollout(jax.random.PRNGKey(3), task, noisy_linear, params)
    states, actions, rewards, total, length = python_loop_rollout(task, noisy_linear, params, jax.random.PRNGKey(3))
    np.testing.assert_allclose(traj.states.x, states, rtol=2e-5, atol=1e-4)
    np.testing.assert_allclose(traj.actions, actions, rtol=2e-5, atol=1e-4)
    np.testing.assert_allclose(traj.rewards, rewards, rtol=2e-4, atol=1e-3)
    assert int(traj.length) == length
    assert float(traj.episode_return) == pytest.approx(total, rel=2e-4)
    assert traj.extras["noise"].shape == (40, task.spec.action_dim)


def test_done_masking_semantics():
    task = registry.make("balance-4link", control_noise_std=0.0)
    traj = ro.rollout(jax.random.PRNGKey(0), task, policies.constant, jnp.zeros(4))
    n = int(traj.length)
    assert bool(traj.terminated) and 1 <= n < task.spec.horizon
    dones = np.asarray(traj.dones)
    assert not dones[: n - 1].any() and dones[n - 1 :].all()
    np.testing.assert_array_equal(np.asarray(traj.rewards)[n:], 0.0)
    frozen = np.asarray(traj.states.x)[n:]
    np.testing.assert_array_equal(frozen, np.broadcast_to(np.asarray(traj.final_state.x), frozen.shape))
    # eq. 8.6: t_s = (length − 1) dt, x_{t_s} = the state before the fall
    x_ts = np.asarray(traj.states.x)[n - 1]
    expected = -(2e3 * ((n - 1) * 0.01 - 5.0) ** 2 + 1e3 * (x_ts[:4] ** 2).sum() + 10 * (x_ts[4:] ** 2).sum())
    assert float(traj.terminal_reward) == pytest.approx(expected, rel=1e-5)
    assert float(traj.episode_return) == pytest.approx(float(traj.rewards.sum()) + expected, rel=1e-5)


def test_nonfinite_episode_is_worst_not_poison():
    task = registry.make("pendulum-swingup")
    traj = ro.rollout(jax.random.PRNGKey(0), task, nan_at_three, jnp.zeros(1))
    assert bool(traj.nonfinite) and not bool(traj.terminated)
    assert float(traj.episode_return) == -np.inf
    assert int(traj.length) == 4  # the failing step counts as executed
    assert bool(jnp.isfinite(traj.states.x).all()) and bool(jnp.isfinite(traj.rewards).all())
    stats = ro.summarize(jax.tree.map(lambda x: x[None], traj))
    assert int(stats["nonfinite_count"]) == 1


def test_batch_equals_single_and_params_batched():
    task = registry.make("via-point")
    keys = ro.episode_keys(jax.random.PRNGKey(1), 5)
    params = linear_params(task)
    batch = ro.rollout_batch(keys, task, noisy_linear, params, mesh=None)
    assert batch.states.x.shape == (5, 50, 2) and batch.actions.shape == (5, 50, 1)
    for i in range(5):
        one = ro.rollout(keys[i], task, noisy_linear, params)
        np.testing.assert_allclose(batch.states.x[i], one.states.x, rtol=1e-5, atol=1e-5)
        assert float(batch.episode_return[i]) == pytest.approx(float(one.episode_return), rel=1e-5)
    per_episode = jnp.arange(5, dtype=jnp.float32)[:, None]
    out = ro.rollout_batch(keys, task, policies.constant, per_episode, params_batched=True, mesh=None)
    np.testing.assert_array_equal(out.actions[:, :, 0], np.repeat(np.arange(5)[:, None], 50, axis=1))


def test_population_of_parameters_times_noisy_episodes():
    task = registry.make("via-point", horizon=40)
    population = jnp.arange(3, dtype=jnp.float32)[:, None]  # λ = 3 constant accelerations
    keys = ro.episode_keys(jax.random.PRNGKey(2), 3 * 4).reshape(3, 4, -1)  # raw keys: (λ, n, 2)
    out = ro.rollout_population(keys, task, policies.constant, population, record="full", mesh=None)
    assert out.episode_return.shape == (3, 4) and out.actions.shape == (3, 4, 40, 1)
    np.testing.assert_array_equal(out.actions[:, :, 0, 0], np.repeat(np.arange(3)[:, None], 4, axis=1))
    one = ro.rollout(keys[1, 2], task, policies.constant, population[1])
    assert float(out.episode_return[1, 2]) == pytest.approx(float(one.episode_return), rel=1e-5)
    # what reached the plant (σ = 20 control noise): the engine's environment keys recompute it,
    # and the recorded states follow from it exactly
    applied = jax.vmap(task.applied_control)(ro.environment_keys(keys[1, 2], 40), out.actions[1, 2])
    assert float(jnp.std(applied - out.actions[1, 2])) > 5.0
    x = out.states.x[1, 2]
    follows = jax.vmap(lambda x_, u_: task.constrain(task.advance(task.derivative, x_, u_)))(x[:-1], applied[:-1])
    np.testing.assert_allclose(follows, x[1:], rtol=1e-6, atol=1e-6)
    with pytest.raises(ValueError, match="n_steps=0"):
        ro.environment_keys(keys[0, 0], 0)
    with pytest.raises(ValueError, match="population needs a leading axis of size λ=3"):
        ro.rollout_population(keys, task, policies.constant, jnp.zeros((2, 1)))


def test_compiled_rollout_equals_rollout_batch():
    task = registry.make("balance-2link", horizon=30)
    params = policies.uniform_params(task)
    keys = ro.episode_keys(jax.random.PRNGKey(5), 6)
    compiled = ro.compile_rollout(task, policies.uniform_random, record="full", mesh=None)
    a = compiled(keys, params)
    b = ro.rollout_batch(keys, task, policies.uniform_random, params, record="full", mesh=None)
    np.testing.assert_allclose(a.states.x, b.states.x, rtol=1e-5, atol=1e-5)
    np.testing.assert_array_equal(a.length, b.length)
    with pytest.raises(ValueError, match="leading axis of size B=6"):
        ro.compile_rollout(task, policies.constant, params_batched=True, mesh=None)(keys, jnp.zeros((5, 2)))


def test_no_recompilation_on_second_call():
    task = registry.make("acrobot-swingup", horizon=10)
    params = policies.uniform_params(task)
    ro.rollout_batch(ro.episode_keys(jax.random.PRNGKey(0), 8), task, policies.uniform_random, params, mesh=None)
    size = ro._rollout_many._cache_size()
    task2 = registry.make("acrobot-swingup", horizon=10, c2=0.5)  # new params, same config
    ro.rollout_batch(ro.episode_keys(jax.random.PRNGKey(1), 8), task2, policies.uniform_random, params, mesh=None)
    assert ro._rollout_many._cache_size() == size


def test_value_errors():
    task = registry.make("pendulum-swingup")
    key = jax.random.PRNGKey(0)
    with pytest.raises(ValueError, match=r"policy action .* must have shape \(1,\)"):
        ro.rollout(key, task, policies.constant, jnp.zeros(2))
    with pytest.raises(ValueError, match="record='everything'"):
        ro.rollout(key, task, policies.constant, jnp.zeros(1), record="everything")
    with pytest.raises(ValueError, match="horizon=0"):
        ro.rollout(key, task, policies.constant, jnp.zeros(1), horizon=0)
    with pytest.raises(ValueError, match="params_batched=True needs a leading axis of size B=4"):
        ro.rollout_batch(ro.episode_keys(key, 4), task, policies.constant, jnp.zeros((3, 1)), params_batched=True)
    with pytest.raises(ValueError, match="does not implement the Task protocol"):
        ro.rollout(key, "pendulum", policies.constant, jnp.zeros(1))
    with pytest.raises(ValueError, match="n_episodes=0"):
        ro.episode_keys(key, 0)


# The sharded rollout on 4 forced devices (padding, the early exit's all-reduce, compile_rollout) is
# checked in the one 4-device interpreter of tests/test_sharding.py (tests/sharding_driver.py).


# --- stateful policies ----------------------------------------------------------------------

import dataclasses  # noqa: E402


@dataclasses.dataclass(frozen=True)
class IntegralPolicy:
    """A PI controller on the first n observations (the joint angles): u = −kp q − ki Σ q dt,
    the integral its policy state; init starts the integral at the first observation (so init
    sees the reset state)."""

    dt: float
    n: int

    def init(self, key, params, obs):
        del key, params
        return {"integral": obs[: self.n] * self.dt, "steps": jnp.zeros((), jnp.int32)}

    def act(self, params, policy_state, obs, t, key):
        kp, ki = params
        integral = policy_state["integral"]
        action = -kp * obs[: self.n] - ki * integral
        new = {"integral": integral + obs[: self.n] * self.dt, "steps": policy_state["steps"] + 1}
        return action, new, {"integral": integral}


def _integral_reference(task, policy, params, key):
    """The stateful semantics as a Python loop (frozen after the end, like the task state)."""
    reset_key, run_key = jax.random.split(key)
    state = task.reset(reset_key)
    pstate = policy.init(jax.random.fold_in(run_key, 2**31 - 1), params, task.observe(state))
    done, total, actions, integrals = False, 0.0, [], []
    for t in range(task.spec.horizon):
        policy_key, env_key = jax.random.split(jax.random.fold_in(run_key, t))
        action, new_pstate, extras = policy.act(params, pstate, task.observe(state), jnp.int32(t), policy_key)
        actions.append(jnp.clip(action, task.action_low, task.action_high))
        integrals.append(extras["integral"])
        if done:
            continue
        nxt, reward, terminated = task.step(env_key, state, actions[-1])
        total += float(reward)
        state, pstate, done = nxt, new_pstate, bool(terminated)
    return np.asarray(actions), total, np.asarray(integrals)


def test_stateful_policy_carries_and_freezes_its_state():
    task = registry.make("balance-2link", horizon=120)  # falls within the horizon: tests freezing
    policy = IntegralPolicy(dt=task.spec.dt, n=2)
    params = (jnp.float32(-200.0), jnp.float32(5.0))  # positive feedback: it falls early
    key = jax.random.PRNGKey(3)
    traj = ro.rollout(key, task, policy, params)
    actions, total, integrals = _integral_reference(task, policy, params, key)
    assert int(traj.length) < 120  # it fell: the policy state must stop with the episode
    np.testing.assert_allclose(traj.actions, actions, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(traj.extras["integral"], integrals, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(np.sum(traj.rewards), total, rtol=1e-5)  # the return adds the terminal reward
    frozen = integrals[int(traj.length) :]
    assert np.all(frozen == frozen[0])  # unchanged after the end
    # batched and batched-params runs agree with the single episode
    keys = jnp.stack([key, jax.random.PRNGKey(4)])
    batch = ro.rollout_batch(keys, task, policy, params)
    np.testing.assert_allclose(batch.actions[0], traj.actions, rtol=1e-5, atol=1e-5)  # float32, batched
    per_episode = jax.tree.map(lambda x: jnp.stack([x, x]), params)
    again = ro.rollout_batch(keys, task, policy, per_episode, params_batched=True, record="summary")
    np.testing.assert_allclose(again.episode_return, batch.episode_return, rtol=1e-6)


def test_stateful_policy_with_a_bad_act_is_a_value_error():
    @dataclasses.dataclass(frozen=True)
    class TwoOutputs:
        def init(self, key, params, obs):
            return jnp.zeros(())

        def act(self, params, policy_state, obs, t, key):
            return jnp.zeros(1), policy_state

    with pytest.raises(ValueError, match=r"must return \(action, policy_state, extras: dict\)"):
        ro.rollout(jax.random.PRNGKey(0), registry.make("pendulum-swingup", horizon=3), TwoOutputs(), None)


@dataclasses.dataclass(frozen=True)
class Budgeted:
    """Constant torque 0.5 that ends the episode itself: ``stop`` before step ``params["before"]``
    or after step ``params["after"]``; ``observe`` sums the rewards and keeps the last next
    observation it saw, as an SMDP executor accumulates its segments."""

    def init(self, key, params, obs):
        del key, params
        false = jnp.zeros((), bool)
        return {"sum": jnp.zeros(()), "seen": jnp.zeros_like(obs), "n": jnp.zeros((), jnp.int32), "before": false,
                "after": false}  # fmt: skip

    def act(self, params, policy_state, obs, t, key):
        return jnp.full((1,), 0.5), policy_state | {"before": t >= params["before"]}, {}

    def observe(self, params, policy_state, transition):
        tr = transition
        return policy_state | {
            "sum": policy_state["sum"] + tr.reward,
            "seen": jnp.where(tr.active, tr.next_observation, policy_state["seen"]),
            "n": policy_state["n"] + tr.active.astype(jnp.int32),
            "after": policy_state["after"] | (tr.active & (tr.t == params["after"])),
        }

    def stop(self, params, policy_state):
        return policy_state["before"] | policy_state["after"]


def test_observe_and_stop_hooks():
    task = registry.make("pendulum-swingup", horizon=12)
    params = {"before": jnp.array([5, 99]), "after": jnp.array([99, 6])}  # stop before step 5 / after step 6
    keys = ro.episode_keys(jax.random.PRNGKey(0), 2)
    traj = ro.rollout_batch(keys, task, Budgeted(), params, params_batched=True, mesh=None)
    plain = ro.rollout_batch(keys, task, policies.constant, jnp.full((1,), 0.5), mesh=None)
    np.testing.assert_array_equal(traj.length, [5, 7])  # step 5 did not run; step 6 ran, then the end
    np.testing.assert_array_equal(traj.dones, np.arange(12)[None] >= np.array([[5], [6]]))
    assert not traj.terminated.any() and not traj.nonfinite.any()
    for i, n in enumerate([5, 7]):
        np.testing.assert_array_equal(traj.rewards[i, :n], plain.rewards[i, :n])
        np.testing.assert_array_equal(traj.rewards[i, n:], 0.0)
        np.testing.assert_array_equal(traj.final_state.x[i], plain.states.x[i, n])  # frozen after the end
    state = traj.policy_state  # the policy's final state comes back
    np.testing.assert_array_equal(state["n"], [5, 7])
    np.testing.assert_allclose(state["sum"], traj.rewards.sum(1), rtol=1e-6)
    np.testing.assert_allclose(state["sum"], traj.episode_return, rtol=1e-6)
    np.testing.assert_array_equal(state["seen"], jax.vmap(task.observe)(traj.final_state))
    # params_batched may be a pytree prefix of params (a shared subtree: the SMDP executor's β)
    assert ro.check_batch({"before": jnp.array([5, 5]), "after": 99}, keys, {"before": True, "after": False}) == 2
    with pytest.raises(ValueError, match="not a pytree prefix of params"):
        ro.check_batch(params, keys, {"before": True})
    with pytest.raises(ValueError, match="leading axis of size B=2 on every batched leaf"):
        ro.check_batch({"before": jnp.array([5, 5, 5]), "after": 99}, keys, {"before": True, "after": False})


def gain_or_nan(params, obs, t, key):
    """u = g q₁ (a falling controller for g > 0), NaN from step ``params[1]`` on."""
    gain, nan_from = params
    return jnp.where(t >= nan_from, jnp.nan, gain * obs[:2])


def test_host_driven_rollout_equals_rollout_batch():
    task = registry.make("balance-2link", horizon=60)
    gains, nan_from = jnp.array([0.0, 2000.0, 0.0]), jnp.array([99, 99, 3])  # 1 falls, 2 turns non-finite
    keys = ro.episode_keys(jax.random.PRNGKey(1), 3)
    want = ro.rollout_batch(keys, task, gain_or_nan, (gains, nan_from), params_batched=True, mesh=None)

    def act_batch(obs, t):  # the same policy on the host (numpy)
        u = np.asarray(gains)[:, None] * obs[:, :2]
        return np.where(t >= np.asarray(nan_from)[:, None], np.nan, u)

    got = ro.rollout_host(keys, task, act_batch)
    assert bool(want.terminated[1]) and int(want.length[1]) < 60
    assert bool(want.nonfinite[2]) and int(want.length[2]) == 4  # the failing step counts
    for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(want), strict=True):
        if np.issubdtype(np.asarray(a).dtype, np.floating):
            np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-6)
        else:
            np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError, match=r"must have shape \(3, 2\)"):
        ro.rollout_host(keys, task, lambda obs, t: np.zeros((3, 1)), horizon=2)
