"""Shared tests for every registered task (a new entry is covered automatically)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mpjax.cli import DEMO_QUICK
from mpjax.host import study
from mpjax.task import TaskState
from mpjax.types import Task
from tasks import registry
from tests.conftest import float64

NAMES = registry.names()


def _one_step(task, key):
    state = task.reset(key)
    action = 0.5 * jnp.where(jnp.isfinite(task.action_high), task.action_high, 1.0)
    next_state, reward, terminated = task.step(key, state, action.astype(task.action_low.dtype))
    return state, task.observe(state), next_state, reward, terminated


# float64 of the MJX twins is exercised by the cross-validation in test_sim.py (each MJX
# program costs seconds to compile on the CI machine)
CASES = [(n, d) for n in NAMES for d in ("float32", "float64") if not (n.endswith("-mjx") and d == "float64")]


def _check_spec(task, name, dtype):
    assert isinstance(task, Task)
    spec = task.spec
    assert spec.name == name and spec.backend in ("analytic", "mjx")
    assert task.action_low.shape == task.action_high.shape == (spec.action_dim,)
    assert task.action_low.dtype == jnp.dtype(dtype)
    return spec


# the tasks ``mpjax demo`` shows by default: every analytic task and the first MJX twin (the other
# twins' float32 programs cost 15-40 s each to compile on a 2-core CPU; their physics is
# cross-checked in float64 by tests/test_sim.py, their float32 episodes run in the mjx-rollout
# benchmark and ``mpjax demo --all-mjx``)
DEMO_NAMES = [n for n in NAMES if not n.endswith("-mjx")] + [n for n in NAMES if n.endswith("-mjx")][:1]


@pytest.mark.xdist_group("demo")  # on the demo's worker: these reuse its compiled rollouts
@pytest.mark.parametrize("name", DEMO_NAMES)
def test_float32_episodes_through_the_demo_program(name):
    """Every task's float32 episodes that the demo shows, through the one program the demo's
    rollout study compiles for it (so the demo test reuses this compilation, and the other way
    round)."""
    task = registry.make(name)
    spec = _check_spec(task, name, "float32")
    n = DEMO_QUICK["mjx_episodes"] if spec.backend == "mjx" else DEMO_QUICK["episodes"]
    keys = jax.random.split(jax.random.PRNGKey(0), n)
    _, params = study.study_policy("random", task)
    compiled, _ = study.compile_full_rollout(keys, task, params)
    traj = compiled(keys, task, params)
    T, f32 = spec.horizon, jnp.dtype("float32")
    assert traj.states.x.shape == (n, T, spec.state_dim) and traj.states.x.dtype == f32
    assert traj.states.context.shape == (n, T, spec.context_dim)
    assert traj.observations.shape == (n, T, spec.obs_dim) and traj.observations.dtype == f32
    assert traj.actions.shape == (n, T, spec.action_dim) and traj.rewards.shape == (n, T)
    assert traj.rewards.dtype == f32 and traj.dones.dtype == jnp.bool_
    # the final state is kept as compact as the recorded ones ([qpos, qvel] of an MJX task, not its mjx.Data)
    assert isinstance(traj.final_state, TaskState) and traj.final_state.x.shape == (n, spec.state_dim)
    np.testing.assert_array_equal(traj.states.t[:, 0], np.zeros(n))  # the recorded pre-step states
    if T > 1:
        np.testing.assert_array_equal(traj.states.t[:, 1], np.ones(n))
    assert not bool(traj.nonfinite.any()) and bool(jnp.isfinite(traj.episode_return).all())
    assert bool(jnp.isfinite(traj.states.x[:, 0]).all())
    low, high = task.action_low[None, None], task.action_high[None, None]
    assert bool(((traj.actions >= low) & (traj.actions <= high)).all())


@pytest.mark.parametrize("name", [n for n, d in CASES if d == "float64"])
def test_float64_shapes_dtypes_jit_vmap(name):
    with float64():
        task = registry.make(name, dtype="float64")
        spec = _check_spec(task, name, "float64")
        keys = jax.random.split(jax.random.PRNGKey(0), 3)
        state, obs, nxt, reward, term = jax.jit(jax.vmap(lambda k: _one_step(task, k)))(keys)
        want = jnp.dtype("float64")
        assert state.x.shape == (3, spec.state_dim) and state.x.dtype == want
        assert state.context.shape == (3, spec.context_dim)
        assert obs.shape == (3, spec.obs_dim) and obs.dtype == want
        assert nxt.x.shape == (3, spec.state_dim) and nxt.x.dtype == want
        assert reward.shape == (3,) and reward.dtype == want
        assert term.shape == (3,) and term.dtype == jnp.bool_
        np.testing.assert_array_equal(nxt.t, np.ones(3))
        assert bool(jnp.isfinite(nxt.x).all()) and bool(jnp.isfinite(reward).all())


@pytest.mark.parametrize("name", NAMES)
def test_wrong_action_shape_is_a_value_error(name):
    task = registry.make(name)
    state = jax.eval_shape(task.reset, jax.random.PRNGKey(0))  # the check runs at trace time
    with pytest.raises(ValueError, match=r"action .* must have shape"):
        jax.eval_shape(task.step, jax.random.PRNGKey(0), state, jnp.zeros(task.spec.action_dim + 1))


def test_unknown_task_and_override_names():
    with pytest.raises(ValueError, match="unknown task 'pendulum'.*pendulum-swingup"):
        registry.make("pendulum")
    with pytest.raises(ValueError, match="unknown parameter 'c3'.*c1, c2"):
        registry.make("pendulum-swingup", c3=1.0)
    with pytest.raises(ValueError, match="unknown parameter 'chain.weight'"):
        registry.make("balance-4link", **{"chain.weight": 1.0})


def test_overrides_change_config_and_params():
    task = registry.make("pendulum-swingup", c2=0.025, horizon=20, start="random")
    assert float(task.params.c2) == pytest.approx(0.025) and task.spec.horizon == 20
    heavy = registry.make("balance-2link", **{"chain.mass": [40.0, 30.0]})
    np.testing.assert_allclose(heavy.params.chain.mass, [40.0, 30.0])
    assert registry.entry("via-point").default_config().dt == 0.01


def test_bad_values_and_bounds_are_value_errors():
    with pytest.raises(ValueError, match=r"low=\[5.0\] must be < high=\[-5.0\]"):
        registry.make("pendulum-swingup", action_low=[5.0], action_high=[-5.0])
    with pytest.raises(ValueError, match="horizon=0"):
        registry.make("acrobot-swingup", horizon=0)
    with pytest.raises(ValueError, match="start='top'"):
        registry.make("pendulum-swingup", start="top")
    with pytest.raises(ValueError, match="integrator='midpoint'"):
        registry.make("via-point", integrator="midpoint")
    with pytest.raises(ValueError, match="push_low=.*must be <= push_high"):
        registry.make("balance-2link", push_low=10.0, push_high=5.0)
    with pytest.raises(ValueError, match="parameter 'goal' must have shape"):
        registry.make("puddle-2d", goal=[0.5, 0.5, 0.5])
    with pytest.raises(ValueError, match="via_time"):
        registry.make("via-point", via_time=0.305)
    with jax.enable_x64(False), pytest.raises(ValueError, match="float64"):
        registry.make("cannon", dtype="float64")


def test_task_constants_of_the_seeds():
    pend = registry.make("pendulum-swingup")
    assert pend.spec.dt == 0.05 and pend.spec.horizon == 150
    np.testing.assert_allclose(pend.action_high, [5.0])
    acro = registry.make("acrobot-swingup")
    assert acro.spec.dt == 0.1 and acro.spec.horizon == 100
    p2 = registry.make("puddle-2d")
    assert p2.spec.dt == 0.1 and p2.spec.horizon == 50 and p2.spec.state_dim == 4
    np.testing.assert_allclose(p2.action_high, [2.0, 2.0])
    assert registry.make("puddle-3d").spec.state_dim == 6
    via = registry.make("via-point")
    assert via.spec.horizon == 50 and float(via.params.control_weight) == pytest.approx(0.005)
    b4 = registry.make("balance-4link")
    np.testing.assert_allclose(b4.action_high, [70, 500, 500, 250])
    assert float(b4.params.control_noise_std) == 10.0 and b4.spec.horizon * b4.spec.dt == pytest.approx(5.0)
    np.testing.assert_allclose(registry.make("cannon").action_high, [np.pi / 2, 10.0])


def test_acrobot_angle_origin_moves_the_wrap_off_the_goal():
    x = jnp.array([jnp.pi - 0.1, 0.2, 1.0, -1.0])  # near upright
    bottom = registry.make("acrobot-swingup").observe_x(x)
    goal = registry.make("acrobot-swingup", angle_origin="goal").observe_x(x)
    np.testing.assert_allclose(bottom, [np.pi - 0.1, 0.2, 1.0, -1.0], atol=1e-6)
    np.testing.assert_allclose(goal, [-0.1, 0.2, 1.0, -1.0], atol=1e-6)
    with pytest.raises(ValueError, match="angle_origin"):
        registry.make("acrobot-swingup", angle_origin="top")


def test_puddle_boundary_stops_and_penalises():
    task = registry.make("puddle-2d")
    state = TaskState(x=jnp.array([0.99, 0.5, 1.0, 0.3]), context=jnp.zeros(0), t=jnp.zeros((), jnp.int32))
    nxt, reward, _ = task.step(jax.random.PRNGKey(0), state, jnp.array([2.0, 0.0]))
    np.testing.assert_allclose(nxt.x, [1.0, 0.53, 0.0, 0.0], atol=1e-6)  # clipped into the box, stopped
    free = task.step(jax.random.PRNGKey(0), state.replace(x=jnp.array([0.5, 0.2, 0.0, 0.0])), jnp.zeros(2))[1]
    assert float(reward) < float(free) - 4.0  # the −5 boundary reward
    # the puddle penalty: standing in the core of the horizontal puddle costs 40 · 0.1
    core = state.replace(x=jnp.array([0.3, 0.75, 0.0, 0.0]))
    off = state.replace(x=jnp.array([0.3, 0.5, 0.0, 0.0]))
    r_core = task.step(jax.random.PRNGKey(0), core, jnp.zeros(2))[1]
    r_off = task.step(jax.random.PRNGKey(0), off, jnp.zeros(2))[1]
    dist_core, dist_off = (0.6**2 + 0.15**2), (0.6**2 + 0.4**2)
    assert float(r_core) == pytest.approx(-dist_core - 40 * 0.1, rel=1e-5)
    assert float(r_off) == pytest.approx(-dist_off, rel=1e-5)


def test_balance_push_and_fall():
    task = registry.make("balance-4link", control_noise_std=0.0)
    state = task.reset(jax.random.PRNGKey(0))
    assert float(state.context[0]) == 25.0
    np.testing.assert_allclose(state.x[:4], 0.0)
    # zero torque: the knee hyper-extends past −0.05 rad within a few steps -> fall
    fell_at = None
    for t in range(20):
        state, _, fallen = task.step(jax.random.PRNGKey(t), state, jnp.zeros(4))
        if bool(fallen):
            fell_at = t
            break
    assert fell_at is not None and fell_at < 10
