"""brax interoperability: any mpjax task as a brax Env, trained by brax's own ES."""

import jax
import jax.numpy as jnp
import pytest

from mpjax import rollout as ro
from mpjax.brax_env import TaskEnv
from tasks import registry


def test_env_protocol_and_terminal_reward():
    env = TaskEnv(registry.make("via-point", control_noise_std=0.0))
    assert (env.observation_size, env.action_size, env.backend) == (2, 1, "mpjax-analytic")
    state = jax.jit(env.reset)(jax.random.PRNGKey(0))
    step = jax.jit(env.step)
    total = 0.0
    for _ in range(env.horizon):
        state = step(state, jnp.zeros(1))
        total += float(state.reward)
    assert total == pytest.approx(-104000.0)  # includes the terminal cost, as mpjax's return does


def test_brax_es_trainer_runs_on_the_pendulum():
    from brax.training.agents.es import train as es

    env = TaskEnv(registry.make("pendulum-swingup"))
    progress = []
    with jax.numpy_rank_promotion("allow"):  # brax's trainer broadcasts implicitly
        make_policy, params, _ = es.train(
            env,
            num_timesteps=8 * 150 * 3,
            episode_length=env.horizon,
            population_size=8,
            num_eval_envs=2,
            num_evals=2,
            seed=0,
            deterministic_eval=True,
            progress_fn=lambda step, m: progress.append(float(m["eval/episode_reward"])),
        )
    assert len(progress) == 2 and all(-3000.0 < r < 0.0 for r in progress)
    # the trained brax policy, rolled out by mpjax, scores what brax's evaluator reported
    inference = make_policy(params, deterministic=True)

    def brax_policy(p, obs, t, key):
        return env._action(inference(obs, key)[0])

    traj = ro.rollout(jax.random.PRNGKey(1), env.task, brax_policy, None, record="summary")
    assert float(traj.episode_return) == pytest.approx(progress[-1], rel=1e-4)
