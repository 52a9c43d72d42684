"""gymnasium interoperability: any task as a gymnasium Env and a one-call VectorEnv."""

import jax
import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402
from gymnasium.vector import SyncVectorEnv  # noqa: E402

from mpjax import rollout as ro  # noqa: E402
from mpjax.gym_env import TaskGymEnv, TaskVectorEnv  # noqa: E402
from tasks import registry  # noqa: E402


@pytest.mark.parametrize("name", registry.names())
def test_every_task_has_gymnasium_spaces(name):
    task = registry.make(name)
    env = TaskGymEnv(task)
    spec = task.spec
    assert env.observation_space.shape == (spec.obs_dim,) and env.action_space.shape == (spec.action_dim,)
    finite = np.isfinite(np.asarray(task.action_low)) & np.isfinite(np.asarray(task.action_high))
    assert np.all(env.action_space.low[finite] == -1.0) and np.all(env.action_space.high[finite] == 1.0)


# check_env's advice (not an API failure) about unbounded Boxes: the task states are unbounded
# (the tasks document their ranges, they do not bound them) and via-point's action is unbounded
# (so not "symmetric and normalized")
@pytest.mark.filterwarnings("ignore:.*A Box (observation|action) space (minimum|maximum) value is:UserWarning")
@pytest.mark.filterwarnings("ignore:.*we recommend using a symmetric and normalized space:UserWarning")
@pytest.mark.parametrize("name", ["pendulum-swingup", "via-point"])
def test_single_env_passes_gymnasium_check_env(name):
    check_env(TaskGymEnv(registry.make(name)), skip_render_check=True)


def test_return_equals_mpjax_episode_return():
    """Terminal reward folded into the last step: the gym return is mpjax's episode_return."""
    task = registry.make("via-point", control_noise_std=0.0)
    env = TaskGymEnv(task, rescale_actions=False)
    env.reset(seed=0)
    total, steps, truncated = 0.0, 0, False
    while not truncated:
        _, reward, terminated, truncated, _ = env.step(np.zeros(1, np.float32))
        total, steps = total + reward, steps + 1
        assert not terminated
    traj = ro.rollout(jax.random.PRNGKey(0), task, lambda p, o, t, k: np.zeros(1, np.float32), None, record="summary")
    assert steps == task.spec.horizon and total == pytest.approx(float(traj.episode_return), rel=1e-6)


def test_vector_env_equals_sync_vector_env_across_autoresets():
    """One jitted call over B lanes = gymnasium's SyncVectorEnv of single envs (NEXT_STEP
    autoreset, lane i seeded seed + i), over 2.5 episodes of a short, noisy horizon."""
    task = registry.make("pendulum-swingup", horizon=4)
    n = 3
    ours = TaskVectorEnv(task, num_envs=n)
    sync = SyncVectorEnv([lambda: TaskGymEnv(task) for _ in range(n)])
    obs_a, _ = ours.reset(seed=7)
    obs_b, _ = sync.reset(seed=7)
    np.testing.assert_allclose(obs_a, obs_b, rtol=1e-6, atol=1e-6)
    actions = np.random.default_rng(0).uniform(-1, 1, (11, n, 1)).astype(np.float32)
    resets = 0
    for a in actions:
        out_a, out_b = ours.step(a), sync.step(a)
        for x, y in zip(out_a[:4], out_b[:4], strict=True):
            np.testing.assert_allclose(x, y, rtol=1e-5, atol=1e-5)
        resets += int(out_a[3].sum())
    assert resets == 2 * n  # every lane truncated at t = 4 and 8, and restarted after each
    assert ours.observation_space.shape == (n, 2) and ours.action_space.shape == (n, 1)


def test_bad_arguments_name_the_value():
    task = registry.make("pendulum-swingup")
    with pytest.raises(ValueError, match="num_envs"):
        TaskVectorEnv(task, num_envs=0)
    envs = TaskVectorEnv(task, num_envs=2)
    envs.reset(seed=0)
    with pytest.raises(ValueError, match=r"actions must have shape \(2, 1\)"):
        envs.step(np.zeros((3, 1)))
    with pytest.raises(ValueError, match="does not implement the Task protocol"):
        TaskGymEnv("pendulum-swingup")
