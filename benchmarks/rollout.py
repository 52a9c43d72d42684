"""Benchmark ``rollout``: env steps/s of the batched rollout engine vs gymnasium.

Cases: pendulum-swingup (T = 150), acrobot-swingup (T = 100) and balance-4link (T = 500)
at B ∈ {1, 1024, 65536} episodes per call, uniform-random actions, ``record="summary"``,
one compiled call per batch of episodes. Throughput counts B·T step slots (a fallen
balance episode is masked, not skipped, so its slots cost the same).

Peer: gymnasium's ``SyncVectorEnv`` (``make_vec(..., vectorization_mode="sync")``; Pendulum-v1
and Acrobot-v1 have no native vector entry point) with pre-drawn random actions, B ∈
{1, 1024}, run on the host CPU in the same process (on a GPU machine too, where the ratio
compares mpjax on the GPU with gymnasium on that host's CPU). The peer's systems are the
same kind but not the same models (gymnasium's Pendulum-v1: g = 10, |u| ≤ 2, semi-implicit
Euler; Acrobot-v1: l = 1, dt = 0.2, 3 discrete torques, RK4): the comparison is per
environment step. The peer's rate is measured over min(T, 20) steps at B = 1024 (its cost
per step is constant) and extrapolated to the case's B·T steps for ``peer_s``.
"""

from __future__ import annotations

import jax
import numpy as np

from mpjax import policies
from mpjax import rollout as ro
from mpjax.host.bench import Benchmark, register, row, time_jax, time_python

CASES = ("pendulum-swingup", "acrobot-swingup", "balance-4link")
BATCHES = (1, 1024, 65536)
QUICK_BATCHES = (1, 64)
GYM_PEERS = {"pendulum-swingup": "Pendulum-v1", "acrobot-swingup": "Acrobot-v1"}
PEER_BATCHES = (1, 1024)


def _ours(task_name: str, n_episodes: int, horizon: int | None):
    from tasks import registry

    task = registry.make(task_name)
    horizon = horizon or task.spec.horizon
    params = policies.uniform_params(task)
    keys = ro.episode_keys(jax.random.PRNGKey(0), n_episodes)

    def batch(task, params, keys):  # the public entry point, on one device
        out = ro.rollout_batch(
            keys, task, policies.uniform_random, params, horizon=horizon, record="summary", mesh=None
        )
        return out.episode_return

    return time_jax(batch, task, params, keys), horizon


def _gymnasium(env_id: str, n_envs: int, steps: int):
    try:
        import gymnasium as gym
    except ImportError:
        return None
    env = gym.make_vec(env_id, num_envs=n_envs, vectorization_mode="sync")
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    if isinstance(env.single_action_space, gym.spaces.Discrete):
        actions = rng.integers(0, env.single_action_space.n, size=(steps, n_envs))
    else:
        low, high = env.single_action_space.low, env.single_action_space.high
        actions = rng.uniform(low, high, size=(steps, n_envs, *low.shape)).astype(np.float32)

    def episode():
        for a in actions:
            env.step(a)

    timing = time_python(episode)
    env.close()
    return timing


def run(quick: bool, sizes: tuple[int, ...] | None = None) -> list[dict]:
    rows = []
    for name in CASES:
        for n in sizes or (QUICK_BATCHES if quick else BATCHES):
            timing, horizon = _ours(name, n, 10 if quick else None)
            steps = n * horizon
            peer = peer_s = peer_rate = None
            if name in GYM_PEERS and (quick or n in PEER_BATCHES):
                peer_steps = horizon if n == 1 else min(horizon, 20)
                gym_timing = _gymnasium(GYM_PEERS[name], n, peer_steps)
                if gym_timing is not None:
                    peer = f"gymnasium SyncVectorEnv({GYM_PEERS[name]})"
                    peer_rate = n * peer_steps / gym_timing.median_s
                    peer_s = steps / peer_rate
            rows.append(
                row(
                    f"{name} B={n}",
                    timing,
                    peer,
                    peer_s,
                    task=name,
                    episodes=n,
                    horizon=horizon,
                    steps_per_s=steps / timing.median_s,
                    peer_steps_per_s=peer_rate,
                )
            )
    return rows


register(
    Benchmark(
        name="rollout",
        description="Env steps/s of mpjax's batched rollout (random actions, one compiled call per batch) "
        "vs gymnasium's SyncVectorEnv on the host CPU.",
        run=run,
        notes=__doc__.split("\n\n", 1)[1].strip(),
    )
)
