"""Any mpjax task (analytic or MJX) as a ``gymnasium.Env`` and as a batched ``gymnasium.vector.VectorEnv``.

    from mpjax.gym_env import TaskGymEnv, TaskVectorEnv
    env = TaskGymEnv(registry.make("pendulum-swingup"))          # one episode at a time
    envs = TaskVectorEnv(registry.make("pendulum-swingup"), num_envs=1024)
    obs, info = envs.reset(seed=0)                               # obs (B, O) numpy
    obs, reward, terminated, truncated, info = envs.step(actions)  # actions (B, A)

The step is :mod:`mpjax.rl_env`'s, shared with the brax wrapper :mod:`mpjax.brax_env` (its
module docstring gives the conventions: actions in [−1, 1] rescaled to finite task bounds
with ``rescale_actions``, the task's terminal reward added on the episode's last step so the
undiscounted return is mpjax's ``episode_return``, ``terminated`` the task's termination and
``truncated`` reaching the task's horizon T). Notation: B environments, O observation size,
A action size.

* :class:`TaskGymEnv`: one environment; ``reset``/``step`` are jitted functions of the task
  (a pytree argument, so envs of one task config share one compiled program). It passes
  ``gymnasium.utils.env_checker.check_env``.
* :class:`TaskVectorEnv`: B environments whose ``step`` is **one jitted call** over the batch
  (the single-environment step vmapped over B, with the reset of the lanes that autoreset
  computed in the same call). Autoreset follows gymnasium's default ``NEXT_STEP`` mode: the
  step after an episode ended resets that lane and returns its first observation with reward
  0 and both flags False. With the same seeds it gives what ``gymnasium.vector.SyncVectorEnv``
  over :class:`TaskGymEnv` copies gives (lane i seeded with ``seed + i``), without B Python
  calls per step.

Seeding: ``reset(seed=s)`` starts the environment's key chain at ``jax.random.PRNGKey(s)``;
every later reset (explicit or automatic) takes the next key of that chain; ``reset()``
without a seed on a fresh environment draws the chain's start from gymnasium's
``np_random``. Observations are the task's dtype (float32 by default); the observation space
is unbounded (the tasks document their state ranges, they do not bound them).
"""

from __future__ import annotations

from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

try:
    import gymnasium
    from gymnasium import spaces
    from gymnasium.vector import AutoresetMode, VectorEnv
    from gymnasium.vector.utils import batch_space
except ImportError as err:  # pragma: no cover - exercised only where gymnasium is absent
    raise ImportError("mpjax.gym_env needs gymnasium (pip install 'gymnasium>=1.4', or mpjax's gym extra)") from err

from mpjax import rl_env
from mpjax._checks import check_int
from mpjax.rollout import tree_where
from mpjax.types import Key, PyTree, Task


def _next_episode(task: Task, chain: Key) -> tuple[Key, PyTree, jax.Array, Key]:
    """Reset with the next key of the environment's chain: (chain, state, obs (O,), rng)."""
    chain, key = jax.random.split(chain)
    state, obs, rng = rl_env.reset(task, key)
    return chain, state, obs, rng


_reset = jax.jit(_next_episode)
_step = jax.jit(rl_env.step, static_argnames="rescale")


@jax.jit
def _vector_reset(task: Task, chains: jax.Array) -> tuple[jax.Array, PyTree, jax.Array, jax.Array]:
    return jax.vmap(lambda c: _next_episode(task, c))(chains)


@partial(jax.jit, static_argnames="rescale")
def _vector_step(
    task: Task,
    chains: jax.Array,
    states: PyTree,
    rngs: jax.Array,
    autoreset: jax.Array,
    actions: jax.Array,
    rescale: bool,
) -> tuple[jax.Array, PyTree, jax.Array, jax.Array, jax.Array, jax.Array, jax.Array]:
    """One step of B lanes; lanes flagged ``autoreset`` (B,) reset instead (NEXT_STEP mode)."""

    def one(chain, state, rng, auto, action):
        nxt, obs, reward, terminated, truncated, rng_next = rl_env.step(task, state, rng, action, rescale)
        chain_r, state_r, obs_r, rng_r = _next_episode(task, chain)
        return (
            jnp.where(auto, chain_r, chain),
            tree_where(auto, state_r, nxt),
            jnp.where(auto, obs_r, obs),
            jnp.where(auto, jnp.zeros_like(reward), reward),
            terminated & ~auto,
            truncated & ~auto,
            jnp.where(auto, rng_r, rng_next),
        )

    return jax.vmap(one)(chains, states, rngs, autoreset, actions)


def _spaces(task: Task, rescale: bool) -> tuple[spaces.Box, spaces.Box]:
    """(observation space, action space) of one environment."""
    rl_env.check_task(task)
    spec = task.spec
    dtype = np.dtype(task.action_low.dtype)
    observation = spaces.Box(-np.inf, np.inf, (spec.obs_dim,), dtype)
    low, high = np.asarray(task.action_low, dtype), np.asarray(task.action_high, dtype)
    if rescale:  # finite bounds are the agent's [-1, 1]; unbounded dimensions pass through
        finite = np.isfinite(low) & np.isfinite(high)
        low, high = np.where(finite, -1.0, low).astype(dtype), np.where(finite, 1.0, high).astype(dtype)
    return observation, spaces.Box(low, high, (spec.action_dim,), dtype)


def _key_of(seed: int | None, rng: np.random.Generator) -> jax.Array:
    if seed is None:
        seed = int(rng.integers(0, 2**31 - 1))
    return jax.random.PRNGKey(seed)


def _check_options(options: dict[str, Any] | None) -> None:
    if options:
        raise ValueError(f"options={options!r}: mpjax environments take no reset options (the task's config does)")


class TaskGymEnv(gymnasium.Env):
    """One environment of ``task`` (module docstring). ``render_mode`` is not supported: use
    ``mpjax render`` for pictures of a rollout."""

    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012 - gymnasium's class attribute

    def __init__(self, task: Task, rescale_actions: bool = True):
        self.task = rl_env.check_task(task)
        self.rescale_actions = bool(rescale_actions)
        self.observation_space, self.action_space = _spaces(task, self.rescale_actions)
        self._chain: jax.Array | None = None
        self._state: PyTree = None
        self._rng: jax.Array | None = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        _check_options(options)
        if seed is not None or self._chain is None:
            self._chain = _key_of(seed, self.np_random)
        self._chain, self._state, obs, self._rng = _reset(self.task, self._chain)
        return np.asarray(obs), {}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        if self._state is None or self._rng is None:
            raise ValueError("TaskGymEnv.step called before reset")
        action = jnp.asarray(action, self.action_space.dtype).reshape(self.action_space.shape)
        self._state, obs, reward, terminated, truncated, self._rng = _step(
            self.task, self._state, self._rng, action, rescale=self.rescale_actions
        )
        return np.asarray(obs), float(reward), bool(terminated), bool(truncated), {}


class TaskVectorEnv(VectorEnv):
    """``num_envs`` environments of ``task`` stepped by one jitted call (module docstring)."""

    metadata: dict[str, Any] = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}  # noqa: RUF012

    def __init__(self, task: Task, num_envs: int, rescale_actions: bool = True):
        check_int("num_envs", num_envs, 1)
        self.task = rl_env.check_task(task)
        self.num_envs = int(num_envs)
        self.rescale_actions = bool(rescale_actions)
        self.single_observation_space, self.single_action_space = _spaces(task, self.rescale_actions)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._chains: jax.Array | None = None
        self._states: PyTree = None
        self._rngs: jax.Array | None = None
        self._autoreset = jnp.zeros((self.num_envs,), bool)

    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed if isinstance(seed, int) else None)
        _check_options(options)
        seeds = [seed + i for i in range(self.num_envs)] if isinstance(seed, int) else seed
        if seeds is not None and len(seeds) != self.num_envs:
            raise ValueError(f"seed: a list of seeds needs num_envs={self.num_envs} entries; got {len(seeds)}")
        if seeds is None and self._chains is not None:
            chains = self._chains  # continue every lane's chain
        else:
            lane_seeds: list[int | None] = list(seeds) if seeds is not None else [None] * self.num_envs
            chains = jnp.stack([_key_of(s, self.np_random) for s in lane_seeds])
        self._chains, self._states, obs, self._rngs = _vector_reset(self.task, chains)
        self._autoreset = jnp.zeros((self.num_envs,), bool)
        return np.asarray(obs), {}

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
        if self._states is None:
            raise ValueError("TaskVectorEnv.step called before reset")
        shape = (self.num_envs, self.task.spec.action_dim)
        actions = jnp.asarray(actions, self.single_action_space.dtype)
        if actions.shape != shape:
            raise ValueError(f"actions must have shape {shape} (num_envs, A); got {actions.shape}")
        self._chains, self._states, obs, reward, terminated, truncated, self._rngs = _vector_step(
            self.task, self._chains, self._states, self._rngs, self._autoreset, actions, rescale=self.rescale_actions
        )
        self._autoreset = terminated | truncated
        return np.asarray(obs), np.asarray(reward), np.asarray(terminated), np.asarray(truncated), {}


__all__ = ["TaskGymEnv", "TaskVectorEnv"]
