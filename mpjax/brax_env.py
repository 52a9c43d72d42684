"""Any mpjax task (analytic or MJX) as a ``brax.envs.Env``, so brax's trainers run on it.

    from mpjax.brax_env import TaskEnv
    from brax.training.agents.es import train as es
    env = TaskEnv(registry.make("pendulum-swingup"))
    make_policy, params, metrics = es.train(env, num_timesteps=..., episode_length=env.horizon)

Mapping of the protocol onto brax's ``State`` (the step itself is :mod:`mpjax.rl_env`'s, shared
with the gymnasium wrapper :mod:`mpjax.gym_env`; its module docstring gives the conventions):

* ``pipeline_state`` is the task's state; ``obs = task.observe(state)``.
* brax policies act in [−1, 1]; with ``rescale_actions`` (default) finite task bounds are
  mapped affinely, a = low + (a' + 1)(high − low)/2 (unbounded dimensions pass through).
* ``done`` is the task's termination; the task's episode-level ``terminal_reward`` is added
  to the reward of the step on which the episode ends (termination or the task's horizon),
  so brax's undiscounted return equals mpjax's ``episode_return``. brax's own
  ``EpisodeWrapper`` (``episode_length=env.horizon``) truncates at the horizon.
* the PRNG key for control noise travels in ``info["rng"]``; the step count is the task
  state's ``t`` (brax's wrappers own ``info["steps"]``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from brax.envs.base import Env, State

from mpjax import rl_env
from mpjax.types import Task


class TaskEnv(Env):
    """Wrap ``task`` (see the module docstring)."""

    def __init__(self, task: Task, rescale_actions: bool = True):
        self._task = rl_env.check_task(task)
        self._rescale = rescale_actions

    @property
    def task(self) -> Task:
        return self._task

    @property
    def horizon(self) -> int:
        return self._task.spec.horizon

    @property
    def observation_size(self) -> int:
        return self._task.spec.obs_dim

    @property
    def action_size(self) -> int:
        return self._task.spec.action_dim

    @property
    def backend(self) -> str:
        return f"mpjax-{self._task.spec.backend}"

    def _action(self, action: jax.Array) -> jax.Array:
        return rl_env.scale_action(self._task, action, self._rescale)

    def reset(self, rng: jax.Array) -> State:
        state, obs, run_key = rl_env.reset(self._task, rng)
        zero = jnp.zeros((), self._task.action_low.dtype)
        return State(pipeline_state=state, obs=obs, reward=zero, done=zero, metrics={}, info={"rng": run_key})

    def step(self, state: State, action: jax.Array) -> State:
        nxt, obs, reward, terminated, _, rng = rl_env.step(
            self._task, state.pipeline_state, state.info["rng"], action, self._rescale
        )
        return state.replace(
            pipeline_state=nxt,
            obs=obs,
            reward=reward.astype(state.reward.dtype),
            done=terminated.astype(state.done.dtype),
            info={**state.info, "rng": rng},
        )
