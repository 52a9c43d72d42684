"""``double-pendulum-swingup`` (thesis Ch. 7 §7.8.2) and the Ch. 7 reward of ``balance-2link``.

The shared registry tests (tests/test_tasks.py) cover both tasks' shapes, dtypes, jit and vmap;
these check the physics, the constants and the rewards.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg
import scipy.signal

from mpjax import policies
from mpjax import rollout as ro
from mpjax.dynamics import nlink
from mpjax.task import TaskState
from tasks import double_pendulum, registry

NAME = "double-pendulum-swingup"


def _state(x):
    x = jnp.asarray(x)
    return TaskState(x=x, context=jnp.zeros((0,), x.dtype), t=jnp.zeros((), jnp.int32))


def _run(task, x0, actions):
    """States after each step (T, 4) of the control sequence ``actions`` (T, 2) from x0."""

    def body(state, u):
        state, _, _ = task.step(jax.random.PRNGKey(0), state, u)
        return state, state.x

    return jax.lax.scan(body, _state(x0), actions)[1]


def test_constants_layout_and_starts():
    task = registry.make(NAME)
    spec = task.spec
    assert (spec.state_dim, spec.action_dim, spec.obs_dim, spec.context_dim) == (4, 2, 4, 0)
    assert spec.dt == 0.05 and spec.horizon == 150 and task.config.substeps == 8
    np.testing.assert_allclose(task.action_high, [10.0, 2.5])
    np.testing.assert_allclose(task.action_low, [-10.0, -2.5])
    chain = task.params.model
    np.testing.assert_allclose(chain.inertia, 0.0)  # point masses
    np.testing.assert_allclose(chain.com, [0.5, 0.5])
    assert float(task.params.c1) == 1.0 and float(task.params.c2) == pytest.approx(0.005)
    assert double_pendulum.FLAT_LAWER_METRIC == (6.36, 3.18, 2.38, 1.06)
    # hanging at rest; the observation wraps the angles, upright is its origin
    bottom = task.reset(jax.random.PRNGKey(0))
    np.testing.assert_allclose(bottom.x, [np.pi, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(nlink.joint_positions(chain, bottom.x[:2])[-1], [0.0, -2.0], atol=1e-6)
    np.testing.assert_allclose(task.observe(bottom), [-np.pi, 0.0, 0.0, 0.0], atol=1e-6)
    wound = _state(jnp.array([2 * np.pi + 0.5, -2 * np.pi - 0.25, 1.0, -2.0]))
    np.testing.assert_allclose(task.observe(wound), [0.5, -0.25, 1.0, -2.0], atol=1e-5)
    rand = registry.make(NAME, start="random")
    x = jax.vmap(lambda k: rand.reset(k).x)(jax.random.split(jax.random.PRNGKey(1), 64))
    assert bool(((x[:, :2] >= -np.pi) & (x[:, :2] < np.pi)).all()) and float(x[:, :2].std()) > 1.0
    np.testing.assert_array_equal(x[:, 2:], 0.0)


def test_bottom_is_an_equilibrium_and_energy_is_conserved_without_torque(x64):
    task = registry.make(NAME, dtype="float64")
    chain = task.params.model
    bottom = task.reset(jax.random.PRNGKey(0)).x
    swing = jnp.array([2.0, -1.0, 0.0, 0.0])  # a large free swing: |q̇| up to 16 rad/s
    xs = jax.jit(jax.vmap(_run, (None, 0, None)))(task, jnp.stack([bottom, swing]), jnp.zeros((80, 2)))  # 4 s
    np.testing.assert_allclose(xs[0], np.broadcast_to(np.asarray(bottom), xs[0].shape), atol=1e-12)
    energy = np.asarray(jax.jit(jax.vmap(nlink.energy, (None, 0)))(chain, xs[1]))
    # no friction: what drifts is RK4's error; measured 2.1e-4 J with 8 sub-steps (20: 2.6e-6 J),
    # against the 39.24 J from bottom to top
    assert np.abs(energy - float(nlink.energy(chain, swing))).max() < 1e-3
    assert float(jnp.abs(xs[1, :, 2:]).max()) > 10.0  # the swing was fast
    # float32: sin(float32(π)) = −8.7e-8 is the only force left at the bottom (q̈ ≈ 3e-6 rad/s²)
    f32 = registry.make(NAME)
    xdot = jax.jit(f32.derivative)(f32.reset(jax.random.PRNGKey(0)).x, jnp.zeros(2, jnp.float32))
    assert float(jnp.abs(xdot).max()) < 1e-5


def test_reward_is_zero_at_the_goal_and_quadratic_elsewhere():
    task = registry.make(NAME)
    key = jax.random.PRNGKey(0)
    _, reward, done = task.step(key, _state(jnp.zeros(4)), jnp.zeros(2))
    assert float(reward) == 0.0 and not bool(done)
    # pre-step state, wrapped angles: −(0.5² + 0.25²) − 0.005 (2² + 1²)
    off = _state(jnp.array([2 * np.pi + 0.5, -0.25, 3.0, 0.0]))
    assert float(task.step(key, off, jnp.array([2.0, -1.0]))[1]) == pytest.approx(-0.3375, rel=1e-5)
    clipped = task.step(key, off, jnp.array([20.0, -5.0]))[1]  # charged at the limits (10, 2.5)
    assert float(clipped) == pytest.approx(-0.3125 - 0.005 * (100 + 6.25), rel=1e-5)
    cheap = registry.make(NAME, c2=0.075)
    assert float(cheap.step(key, off, jnp.array([2.0, -1.0]))[1]) == pytest.approx(-0.3125 - 0.375, rel=1e-5)


def test_linear_balancer_on_the_observation_holds_the_top():
    """u = −K obs (a discrete LQR, clipped to the limits) balances from a small offset: the wrapped
    observation is the balancer's error coordinate."""
    task = registry.make(NAME)
    # the linearisation at the top, discretised with the control's zero-order hold over dt
    a_c, b_c = (np.asarray(m, np.float64) for m in jax.jacfwd(task.derivative, (0, 1))(jnp.zeros(4), jnp.zeros(2)))
    a, b = scipy.signal.cont2discrete((a_c, b_c, np.eye(4), np.zeros((4, 2))), task.spec.dt)[:2]
    q, r = np.diag([1.0, 1.0, 0.1, 0.1]), 0.05 * np.eye(2)
    p = scipy.linalg.solve_discrete_are(a, b, q, r)
    gain = jnp.asarray(np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a), jnp.float32)
    start = task.reset(jax.random.PRNGKey(0)).replace(x=jnp.array([2 * np.pi + 0.15, -0.2, 0.0, 0.0]))

    def body(state, key):
        u = -gain @ task.observe(state)
        state, reward, _ = task.step(key, state, u)
        return state, (reward, u)

    final, (rewards, us) = jax.jit(lambda s: jax.lax.scan(body, s, jax.random.split(jax.random.PRNGKey(0), 100)))(start)
    assert float(jnp.abs(task.observe(final)).max()) < 1e-3
    assert float(rewards[-1]) > -1e-6 and float(jnp.abs(us[0, 0])) > 1.0


# ---------------------------------------------------------------------------------------
# balance-2link with reward="ch7"


def test_ch7_defaults_and_other_rewards_keep_theirs():
    ch7 = registry.make("balance-2link", reward="ch7")
    assert ch7.config.reward == "ch7"
    p = ch7.params
    assert float(p.angle_weight) == 10.0 and float(p.torque_weight) == pytest.approx(1e-3)
    assert float(p.fall_weight) == 1e4 and float(p.velocity_weight) == 0.0
    np.testing.assert_allclose(p.push_high, [25.0])  # the task's push distribution is kept
    ch10 = registry.make("balance-2link").params
    assert float(ch10.torque_weight) == pytest.approx(0.01) and float(ch10.fall_weight) == 2000.0
    assert float(registry.make("balance-4link").params.angle_weight) == 1e3
    with pytest.raises(ValueError, match="reward='ch9'"):
        registry.make("balance-2link", reward="ch9")


def test_ch7_step_reward_fall_and_upright():
    ch7 = registry.make("balance-2link", reward="ch7", horizon=100)
    # per step −dt (c₁|q|² + c₂|u|²) at the pre-step state: −0.01 (10 · 0.05 + 1e-3 · 500)
    state = ch7.reset(jax.random.PRNGKey(0)).replace(x=jnp.array([0.1, 0.2, 0.0, 0.0]))
    _, reward, fallen = ch7.step(jax.random.PRNGKey(0), state, jnp.array([10.0, -20.0]))
    assert float(reward) == pytest.approx(-0.01, rel=1e-5) and not bool(fallen)
    # a 25 N·s push under zero torque falls: −10000 once, on top of the step rewards
    pushed = ch7.replace(params=ch7.params.replace(push_low=jnp.full(1, 25.0), push_high=jnp.full(1, 25.0)))
    traj = ro.rollout(jax.random.PRNGKey(0), pushed, policies.constant, jnp.zeros(2))
    n = int(traj.length)
    assert bool(traj.terminated) and n < 100
    assert float(traj.terminal_reward) == -1e4
    q = np.asarray(traj.states.x)[:n, :2]
    np.testing.assert_allclose(traj.rewards[:n], -0.01 * 10.0 * (q**2).sum(1), rtol=1e-5, atol=1e-9)
    assert float(traj.episode_return) == pytest.approx(float(traj.rewards.sum()) - 1e4, rel=1e-6)
    # unpushed and unactuated, the robot stays exactly upright: no cost and no fall penalty
    still = ch7.replace(params=ch7.params.replace(push_low=jnp.zeros(1), push_high=jnp.zeros(1)))
    traj = ro.rollout(jax.random.PRNGKey(0), still, policies.constant, jnp.zeros(2))
    assert not bool(traj.terminated) and int(traj.length) == 100
    assert float(traj.episode_return) == 0.0
