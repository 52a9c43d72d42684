"""One task as a reinforcement-learning environment: the step that the brax and gymnasium
wrappers (:mod:`mpjax.brax_env`, :mod:`mpjax.gym_env`) share.

Single-instance, pure and jittable (vmap it for a batch), written over the task protocol
(:class:`mpjax.types.Task`). Notation: O observation size, A action size, T the task's horizon.

Conventions (the same for both wrappers):

* Actions: with ``rescale`` an RL agent acts in [−1, 1]; finite task bounds are mapped
  affinely, a = low + (a' + 1)(high − low)/2, and unbounded dimensions pass through
  (:func:`scale_action`). The task then clips to its bounds, as always.
* Rewards: the task's per-step reward; its episode-level ``terminal_reward`` is added to the
  reward of the step on which the episode ends (termination, or step T), so the undiscounted
  return of an episode equals mpjax's ``episode_return`` (:func:`mpjax.rollout.rollout`).
* Episode ends: ``terminated`` is the task's termination; ``truncated`` is reaching the
  horizon T without it (gymnasium's distinction; brax's ``done`` is ``terminated``, and brax's
  ``EpisodeWrapper`` truncates).
* Keys: the environment's key ``rng`` is split at every step for the task's control noise;
  a reset splits its key into the reset's and the episode's ``rng``, as the rollout engine does.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from mpjax.rollout import snapshot
from mpjax.types import EpisodeEnd, Key, PyTree, Task


def check_task(task: object) -> Task:
    """``task`` if it implements the task protocol, else ``ValueError``."""
    if not isinstance(task, Task):
        raise ValueError(f"task={task!r} does not implement the Task protocol")
    return task


def scale_action(task: Task, action: jax.Array, rescale: bool) -> jax.Array:
    """(A,) the task action of an agent's action (A,) in [−1, 1] (identity without ``rescale``)."""
    if not rescale:
        return action
    low, high = task.action_low, task.action_high
    finite = jnp.isfinite(low) & jnp.isfinite(high)
    scaled = low + (jnp.clip(action, -1.0, 1.0) + 1.0) * 0.5 * (high - low)
    return jnp.where(finite, scaled, action).astype(low.dtype)


def reset(task: Task, key: Key) -> tuple[PyTree, jax.Array, Key]:
    """Start an episode: ``(task state, observation (O,), the episode's rng)``."""
    reset_key, rng = jax.random.split(key)
    state = task.reset(reset_key)
    return state, task.observe(state), rng


def step(
    task: Task, state: PyTree, rng: Key, action: jax.Array, rescale: bool
) -> tuple[PyTree, jax.Array, jax.Array, jax.Array, jax.Array, Key]:
    """One environment step of one episode.

    Args:
      task: the task.
      state: its current state (``t`` < T).
      rng: the episode's key (advanced and returned).
      action: (A,) the agent's action (in [−1, 1] with ``rescale``).
      rescale: map the action with :func:`scale_action`.

    Returns:
      ``(next state, observation (O,), reward () with the terminal reward on the last step,
      terminated () bool, truncated () bool, next rng)``.
    """
    rng, key = jax.random.split(rng)
    nxt, reward, terminated = task.step(key, state, scale_action(task, action, rescale))
    steps = nxt.t  # the task state's own step counter
    ends = terminated | (steps >= task.spec.horizon)
    last_valid = jax.tree.map(lambda a, b: jnp.where(terminated, a, b), state, nxt)
    final, last = snapshot(task, nxt), snapshot(task, last_valid)
    end = EpisodeEnd(final_state=final, last_valid_state=last, length=steps, terminated=terminated)
    reward = reward + jnp.where(ends, task.terminal_reward(end), jnp.zeros_like(reward))
    return nxt, task.observe(nxt), reward, terminated, ends & ~terminated, rng


__all__ = ["check_task", "reset", "scale_action", "step"]
