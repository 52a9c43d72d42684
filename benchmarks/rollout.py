"""Benchmark ``rollout``: env steps/s of the batched rollout engine vs gymnasium, and its early exit.

Cases: pendulum-swingup (T = 150), acrobot-swingup (T = 100) and balance-4link (T = 500)
at B ∈ {1, 1024, 65536} episodes per call, uniform-random actions, ``record="summary"``,
one compiled call per batch of episodes, run as the full-horizon scan (``early_exit=False``):
throughput counts B·T step slots (a fallen balance episode is masked, not skipped, so its
slots cost the same), comparable across tasks and with the rows before the early exit.

Peer: gymnasium's ``SyncVectorEnv`` (``make_vec(..., vectorization_mode="sync")``; Pendulum-v1
and Acrobot-v1 have no native vector entry point) with pre-drawn random actions, B ∈
{1, 1024}, run on the host CPU in the same process (on a GPU machine too, where the ratio
compares mpjax on the GPU with gymnasium on that host's CPU). The peer's systems are the
same kind but not the same models (gymnasium's Pendulum-v1: g = 10, |u| ≤ 2, semi-implicit
Euler; Acrobot-v1: l = 1, dt = 0.2, 3 discrete torques, RK4): the comparison is per
environment step. The peer's rate is measured over min(T, 20) steps at B = 1024 (its cost
per step is constant) and extrapolated to the case's B·T steps for ``peer_s``.

Early-exit rows (``early-exit ...``): the engine's default loop, which stops once every
episode of the batch has ended, against its full-horizon scan in the same process, runs
interleaved (``ratio`` = scan / early exit). balance-4link under random actions falls (mean
length ≈ 9 of 500 steps); pendulum-swingup never terminates, so its row is the cost of the
check. B = 20000, ``record="summary"``; balance-4link also with ``record="full"`` at
B = 1024, whose skipped steps are still filled with the policy's actions. ``steps_run`` =
the steps the loop ran (whole chunks of ``chunk``), against ``horizon`` and the episodes'
``length_mean`` / ``length_max``. ``--quick`` runs the pendulum-swingup row only, at B = 64
(a smoke test: its compile is the cheapest).
"""

from __future__ import annotations

from functools import partial

import jax
import numpy as np

from mpjax import policies
from mpjax import rollout as ro
from mpjax.host.bench import Benchmark, register, row, time_interleaved, time_jax, time_python

CASES = ("pendulum-swingup", "acrobot-swingup", "balance-4link")
BATCHES = (1, 1024, 65536)
QUICK_BATCHES = (1, 64)
GYM_PEERS = {"pendulum-swingup": "Pendulum-v1", "acrobot-swingup": "Acrobot-v1"}
PEER_BATCHES = (1, 1024)
EARLY_EXIT_CASES: tuple[tuple[str, ro.Record], ...] = (
    ("balance-4link", "summary"),
    ("pendulum-swingup", "summary"),
    ("balance-4link", "full"),
)
EARLY_EXIT_BATCH = {"summary": 20000, "full": 1024}
QUICK_EARLY_EXIT_BATCH = 64


def _ours(task_name: str, n_episodes: int, horizon: int | None):
    from tasks import registry

    task = registry.make(task_name)
    horizon = horizon or task.spec.horizon
    params = policies.uniform_params(task)
    keys = ro.episode_keys(jax.random.PRNGKey(0), n_episodes)

    def batch(task, params, keys):  # the public entry point, on one device
        out = ro.rollout_batch(
            keys, task, policies.uniform_random, params, horizon=horizon, record="summary", mesh=None, early_exit=False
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


def _early_exit_batch(task, params, keys, record: ro.Record, early_exit: bool):
    # the whole Trajectory: nothing of it may be left out of the program
    return ro.rollout_batch(
        keys, task, policies.uniform_random, params, record=record, mesh=None, early_exit=early_exit
    )


def _early_exit(task_name: str, record: ro.Record, n_episodes: int) -> dict:
    """Early exit vs the full-horizon scan of the same rollouts, runs interleaved."""
    from tasks import registry

    task = registry.make(task_name)
    horizon = task.spec.horizon
    params = policies.uniform_params(task)
    keys = ro.episode_keys(jax.random.PRNGKey(0), n_episodes)
    fast = partial(_early_exit_batch, record=record, early_exit=True)
    scan = partial(_early_exit_batch, record=record, early_exit=False)
    ours, peer = time_interleaved([(fast, (task, params, keys)), (scan, (task, params, keys))])
    length = np.asarray(jax.jit(fast)(task, params, keys).length)  # the program just timed (jit's cache)
    chunk = ro.check_early_exit(policies.uniform_random, True, ro.CHUNK_STEPS, horizon)
    assert chunk is not None  # T > CHUNK_STEPS for these tasks
    # the loop stops after the chunk in which the longest episode ends (at least one chunk)
    chunks_run = min(max(1, -(-int(length.max()) // chunk)), -(-horizon // chunk))
    return row(
        f"early-exit {task_name} B={n_episodes}" + (" full" if record == "full" else ""),
        ours,
        "full-horizon scan (early_exit=False)",
        peer.median_s,
        task=task_name,
        episodes=n_episodes,
        record=record,
        horizon=horizon,
        chunk=chunk,
        length_mean=float(length.mean()),
        length_max=int(length.max()),
        steps_run=chunks_run * chunk,
        peer_compile_s=peer.compile_s,
        peer_runs_s=list(peer.times_s),
    )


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
    for name, record in EARLY_EXIT_CASES[1:2] if quick else EARLY_EXIT_CASES:  # --quick: the cheapest compile
        rows.append(_early_exit(name, record, QUICK_EARLY_EXIT_BATCH if quick else EARLY_EXIT_BATCH[record]))
    return rows


register(
    Benchmark(
        name="rollout",
        description="Env steps/s of mpjax's batched rollout (random actions, one compiled call per batch) "
        "vs gymnasium's SyncVectorEnv on the host CPU; the early exit vs the full-horizon scan.",
        run=run,
        notes=__doc__.split("\n\n", 1)[1].strip(),
    )
)
