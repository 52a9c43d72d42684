"""Benchmark ``mjx-rollout``: mpjax's MJX rollout against raw MJX, MuJoCo C and the analytic model.

Task: ``balance-4link-mjx`` (4 hinges, RK4, physics step 5 ms, frame skip 2, control step
10 ms) over T = 100 control steps (1 s), control noise off, B episodes per compiled call
(B ∈ {64, 1024} on the CPU, {1024, 8192, 65536} on a GPU). Every method replays the same
pre-drawn random torques (10 % of the limits, so the chain stays upright), so all do the
same physics. Rows (one per peer, ``ratio = peer_s / ours_s``):

* ``raw MJX``: ``jit(vmap(make_data → forward → scan(fori_loop(frame_skip, mjx.step))))``
  on the same ``mjx.Model`` from the same initial velocities, with the controls as input:
  what mpjax's task layer costs on top of MJX, ``overhead_pct = 100·(ours/raw − 1)``
  (target ≤ 5 %; the two run interleaved, 7 times each, so both see the same machine).
  Measured like for like in two ways: the model as a jit *argument* (``rollout_batch``;
  the usual ``jit(mjx.step)(m, d)``) and the model *compiled in* as constants
  (``compile_rollout``; raw MJX closing over the model). On the CPU the second is ~3x
  faster: XLA folds the model into the program; on a GPU the two forms ran at the same
  speed, so GPU runs measure the default (argument) form only;
* ``mujoco.rollout``: MuJoCo C's multithreaded rollout with all host CPU threads, on the
  same MJCF (float64, the C engine's precision);
* ``analytic``: the same task on mpjax's analytic backend (the closed-form chain dynamics
  the MJX model was generated from).

Settings for MJX (the known pitfalls): contacts and constraints disabled in the MJCF (no
collision detection, no solver iterations; the joint ranges are termination checks), RK4,
``JAX_DEFAULT_MATMUL_PRECISION=highest`` in timing runs (TF32 matmuls otherwise).
"""

from __future__ import annotations

import os

import jax
import numpy as np

from mpjax import rollout as ro
from mpjax import sim
from mpjax.host.bench import Benchmark, register, row, time_interleaved, time_jax, time_python

TASK = "balance-4link"
HORIZON = 100
CPU_BATCHES = (64, 1024)
GPU_BATCHES = (1024, 8192, 65536)
QUICK_BATCHES = (8,)
CONTROL_SCALE = 0.1


def replay(controls, obs, t, key):
    """Policy that plays back a pre-drawn control sequence (T, A)."""
    return controls[t]


def _controls(task, n: int, horizon: int):
    key = jax.random.PRNGKey(0)
    u = jax.random.uniform(key, (n, horizon, task.spec.action_dim), task.action_low.dtype, -1.0, 1.0)
    return CONTROL_SCALE * u * task.action_high


def _ours_fn(task, horizon, baked: bool):
    """(fn, leading args) of mpjax's rollout: the task as an argument or compiled in."""
    if baked:
        compiled = ro.compile_rollout(task, replay, params_batched=True, horizon=horizon, record="summary", mesh=None)
        return (lambda c, k: compiled(k, c).episode_return), ()

    def run(task, controls, keys):
        out = ro.rollout_batch(
            keys, task, replay, controls, params_batched=True, horizon=horizon, record="summary", mesh=None
        )
        return out.episode_return

    return run, (task,)


def _raw_fn(task, baked: bool):
    """(fn, leading args) of raw MJX: jit(vmap(scan(fori_loop(frame_skip, mjx.step))))."""
    frame_skip = task.config.frame_skip

    def run(model, qvel0, controls):
        def one(qvel, us):
            d = sim.forward(model, sim.make_data(model).replace(qvel=qvel))  # a rollout starts from a state

            def control_step(d, u):
                d = d.replace(ctrl=u)
                return jax.lax.fori_loop(0, frame_skip, lambda _, d: sim.step(model, d), d), None

            return jax.lax.scan(control_step, d, us)[0].qpos

        return jax.vmap(one)(qvel0, controls)

    if baked:
        return (lambda d, c: run(task.model, d, c)), ()
    return run, (task.model,)


def _mujoco_c(task_entry, data0, controls, frame_skip: int):
    import mujoco
    from mujoco import rollout as mj_rollout

    mj_model = sim.load_mjcf(task_entry.mjcf(control_noise_std=0.0))
    threads = os.cpu_count() or 1
    datas = [mujoco.MjData(mj_model) for _ in range(threads)]
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    n = controls.shape[0]
    initial = np.zeros((n, mujoco.mj_stateSize(mj_model, spec)))
    scratch = mujoco.MjData(mj_model)
    qvel = np.asarray(data0.qvel, np.float64)
    for i in range(n):
        scratch.qvel[:] = qvel[i]
        mujoco.mj_getState(mj_model, scratch, initial[i], spec)
    ctrl = np.repeat(np.asarray(controls, np.float64), frame_skip, axis=1)  # hold over the frame skip
    with mj_rollout.Rollout(nthread=threads) as runner:
        timing = time_python(lambda: runner.rollout(mj_model, datas, initial, ctrl))
    return timing, threads


def run(quick: bool, sizes: tuple[int, ...] | None = None) -> list[dict]:
    from tasks import registry

    platform = jax.devices()[0].platform
    batches = sizes or (QUICK_BATCHES if quick else (CPU_BATCHES if platform == "cpu" else GPU_BATCHES))
    horizon = 10 if quick else HORIZON
    entry = registry.entry(f"{TASK}-mjx")
    task = entry.build(control_noise_std=0.0)
    analytic = registry.make(TASK, control_noise_std=0.0)
    rows = []
    for n in batches:
        controls = _controls(task, n, horizon)
        keys = ro.episode_keys(jax.random.PRNGKey(1), n)
        data0 = jax.vmap(lambda k: task.reset(k).data)(keys)
        steps = n * horizon
        common = dict(task=f"{TASK}-mjx", episodes=n, horizon=horizon, frame_skip=task.config.frame_skip)
        # On a GPU both forms run at the same speed (measured at commit a2ff8ce), and each MJX
        # program costs ~35 s to compile there: the GPU run measures the default form only.
        forms = ((False, "model as argument"), (True, "model compiled in"))
        for baked, label in forms if platform == "cpu" else forms[:1]:
            ours_fn, ours_lead = _ours_fn(task, horizon, baked)
            raw_fn, raw_lead = _raw_fn(task, baked)
            ours, raw = time_interleaved(
                [(ours_fn, (*ours_lead, controls, keys)), (raw_fn, (*raw_lead, data0.qvel, controls))], repeats=7
            )
            rows.append(
                row(
                    f"{TASK}-mjx B={n}, {label}",
                    ours,
                    f"raw MJX, {label}",
                    raw.median_s,
                    overhead_pct=100 * (ours.median_s / raw.median_s - 1),
                    peer_compile_s=raw.compile_s,
                    steps_per_s=steps / ours.median_s,
                    peer_steps_per_s=steps / raw.median_s,
                    **common,
                )
            )
        c_timing, threads = _mujoco_c(entry, data0, controls, task.config.frame_skip)
        rows.append(
            row(
                f"{TASK}-mjx B={n}, {label}",
                ours,
                f"mujoco.rollout (MuJoCo C, {threads} threads)",
                c_timing.median_s,
                steps_per_s=steps / ours.median_s,
                peer_steps_per_s=steps / c_timing.median_s,
                **common,
            )
        )
        analytic_fn, analytic_lead = _ours_fn(analytic, horizon, baked=baked)
        analytic_timing = time_jax(analytic_fn, *analytic_lead, controls, keys)
        rows.append(
            row(
                f"{TASK}-mjx B={n}, {label}",
                ours,
                "mpjax analytic backend",
                analytic_timing.median_s,
                peer_compile_s=analytic_timing.compile_s,
                steps_per_s=steps / ours.median_s,
                peer_steps_per_s=steps / analytic_timing.median_s,
                **common,
            )
        )
    return rows


register(
    Benchmark(
        name="mjx-rollout",
        description="Control steps/s of mpjax's MJX-backed rollout vs raw MJX, MuJoCo C (mujoco.rollout) and "
        "mpjax's analytic backend, on the 4-link balancer.",
        run=run,
        notes=__doc__.split("\n\n", 1)[1].strip(),
    )
)
