"""Benchmark ``grasp``: grasp attempts per second of the MJX batched rollout against the same
controller in NumPy on MuJoCo C (``mujoco.rollout``, all host threads), and the grasp-learning
study's time estimated from them (issue 19).

One **attempt** (:mod:`mpjax.grasping.controller`): perception and goal (``init``), then the
reactive reach with preshape (τ = 2 s + 0.2 s settle), the close (≤ 1.5 s), the lift and hold
(1.5 s): T = ``config.horizon`` = 522 control steps of Δt = 10 ms, each 5 MJX steps of 2 ms
(5.22 s simulated, 2610 physics steps); every attempt runs the whole horizon on both sides.
Scene: the box with its default clutter (``make_scene("box", seed=0)``: 6 items), the two
designed box grasps alternating over the batch, the episode keys ``split(PRNGKey(0), B)`` (the
placement and perception noise of :mod:`tasks.grasp_task`; the same keys on both sides).

* **ours**: ``grasp_task.run`` (``rollout_batch`` of the reactive controller on the MJX task,
  float32) jitted as the grasp-learning study jits it — task, policy and constants closed over,
  the keys and the attempts as arguments — one compiled program per B (compile time apart),
  one warm-up, the median of 5 runs, each ended by ``block_until_ready``.
* **peer**: :class:`tasks.grasp_mujoco.MujocoPeer` — the JAX ``init`` (perception, the same
  function, jitted and vmapped: one-off per attempt), then per control step the NumPy port of
  ``act`` (vectorised over the B attempts; its reach fields in blocks over all host threads)
  and one ``mujoco.rollout`` call of ``frame_skip`` steps for all attempts over all host threads
  (float64); the observation from the rollout's last state and sensors, as ``GraspTask.observe``
  builds it. Timed in the same process, warm-up then the median of 5 runs.
* ``ratio`` = peer_s / ours_s for the same B attempts (> 1: MJX is faster);
  ``episodes_per_s`` = ours' attempts/s (``peer_attempts_per_s`` the peer's). Each row also says
  how the two sides' outcomes agree (float32 MJX against float64 MuJoCo C, contacts found by
  different colliders: not bit for bit): the mean rewards, the largest |Δ reward| and the share
  of attempts with the same success.

**The study estimate** (when B = 10, the study's batch, is among the sizes): the grasp-learning
reproduction (``tasks/experiments/grasp_learning.py``, 10 seeds × 3 objects) runs, per object, one
call of its D·10 demonstrations (D = 7 box, 10 can, 25 paddle; the scenes of seeds 0–9 tiled,
``scene_batch``), then T trials (40, 40, 55) as T sequential calls of 10 attempts, one per seed's
clutter layout (inside compiled scans). Each of these calls is measured as such (B = 10 and, on a
GPU, B = 10·D over seeds 0–9, designed grasps); on a CPU a demonstration call counts as D trial
calls (a CPU's time is linear in B: measured 4.6 s per attempt at B = 4, 4.2 at B = 10), and
``--quick`` measures the box's trial call only, which stands for all three objects'. The row
``grasp-learning study`` sums them: ``ours_s`` the rollouts, ``compile_s`` the two programs per
object (the demonstration call and the trial call; the study's scan also compiles CGB's ask and
tell around the latter), ``study_total_s`` both; the target is ≤ 600 s on one GPU
(``target_met``). Not counted: the learner's own work between and inside the calls (CGB's ask
and tell, the ML-II width fit, checkpoints). The reproduction's full mode also runs its two
ablation arms in the same batches (30 attempts per trial call, 3·10·D demonstrations), which this
estimate (the learner's 10 seeds, as the issue states it) leaves out.

Sizes: ``--quick`` B = 2 and the box's study call at B = 10 (two MJX programs: ≈ 10 min on 2 busy
CPU cores, most of it MJX's compiles and its five timed runs at B = 10); full on
a CPU {10, 16, 64}, on a GPU {10, 16, 64, 256, 1024, 4096}; ``--sizes`` replaces them (10 adds
the study rows).

**GPU rows: not measured** (2026-12-24: every device call of the session was refused). One call
fills the scaling rows, a second the study's: ``MPJAX_COMMIT=<sha> bash scripts/gpu_bench.sh
grasp@16:240 grasp@1024:330`` and ``... grasp@10:560`` (six MJX programs: three objects' trial and
demonstration calls). On the CPU the full study runs on MuJoCo C instead
(``grasp-learning``'s default engine there): see ``results/reproduce/grasp-learning``.
"""

from __future__ import annotations

import time
from typing import Any

import jax
import numpy as np

from mpjax.host.bench import MIN_REPEATS, Benchmark, Timing, register, row, time_python

OBJECT, SCENE_SEED = "box", 0
STUDY_BATCH = 10  # the grasp-learning study's calls: one attempt per seed
STUDY_SEEDS = 10
STUDY_TARGET_S = 600.0
QUICK_BATCHES = (2, STUDY_BATCH)
CPU_BATCHES = (STUDY_BATCH, 16, 64)
GPU_BATCHES = (STUDY_BATCH, 16, 64, 256, 1024, 4096)
PER_ATTEMPT_MAX_B = 16  # rows up to this B also list both sides' rewards per attempt


def _time_compiled(fn, *args, repeats: int = MIN_REPEATS) -> tuple[Timing, Any]:
    """bench.time_jax's protocol (compile timed apart, one warm-up, ``repeats`` timed runs ended by
    ``block_until_ready``), returning the last output too (the outcomes compared with the peer's)."""
    if repeats < MIN_REPEATS:
        raise ValueError(f"repeats={repeats} must be >= {MIN_REPEATS} (median of >= 5 runs)")
    t0 = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    compile_s = time.perf_counter() - t0
    out = jax.block_until_ready(compiled(*args))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = jax.block_until_ready(compiled(*args))
        times.append(time.perf_counter() - t0)
    return Timing(compile_s, tuple(times)), out


def _designed(obj: str, b: int) -> tuple[np.ndarray, np.ndarray]:
    from tasks import grasp_task

    n = len(grasp_task.DESIGNED_GRASPS[obj])
    grasps = [grasp_task.designed_grasp(obj, i % n) for i in range(b)]
    return np.stack([p for p, _ in grasps]), np.stack([r for _, r in grasps])


def measure(obj: str, seeds: tuple[int, ...], b: int) -> dict:
    """Both sides on B attempts of ``obj`` in the scenes of ``seeds`` (attempt i in seeds[i % S]).

    Returns a dict: ``ours`` and ``peer`` :class:`Timing`, their outcomes (NumPy), the row's
    descriptive fields."""
    from mpjax.grasping import controller, edges
    from tasks import grasp_scene, grasp_task
    from tasks.grasp_mujoco import MujocoPeer

    if b < 1 or not seeds:
        raise ValueError(f"b={b!r}, seeds={seeds!r}: allowed are b ≥ 1 and at least one seed")
    scenes = [grasp_scene.make_scene(obj, seed=s) for s in seeds]
    config = grasp_task.controller_config(scenes[0])
    params = grasp_task.default_params(config)
    policy = controller.ReactiveGrasp(config)
    which = np.arange(b) % len(scenes)
    if len(scenes) == 1:
        task, axes, scene_edgels = grasp_task.make_task(scenes[0], config), None, edges.scene_model(scenes[0])
    else:
        task, axes, scene_edgels = grasp_task.scene_batch(scenes, config, which)
    pos, rot = _designed(obj, b)
    batch = grasp_task.attempts(scene_edgels, pos, rot)
    keys = jax.random.split(jax.random.PRNGKey(0), b)

    def ours_fn(keys, batch):
        return grasp_task.run(keys, task, policy, params, batch, task_axes=axes)[0]

    ours, out = _time_compiled(ours_fn, keys, batch)
    ours_out = jax.tree.map(np.asarray, out)
    peer = MujocoPeer(scenes, config, params)
    last: dict = {}
    try:
        peer_t = time_python(lambda: last.update(peer.run(keys, batch, which)))
    finally:
        peer.close()
    items = [len(sc.clutter) for sc in scenes]
    scene = (
        f"{obj}, seed {seeds[0]}, {items[0]} clutter items"
        if len(seeds) == 1
        else (f"{obj}, seeds {seeds[0]}–{seeds[-1]} ({min(items)}–{max(items)} clutter items)")
    )
    dt = config.dt
    return {
        "ours": ours,
        "peer": peer_t,
        "ours_out": ours_out,
        "peer_out": last,
        "threads": peer.nthread,
        "fields": dict(
            object=obj,
            scene=scene,
            attempts=b,
            grasps="designed, alternating",
            horizon=task.config.horizon,
            dt=dt,
            physics_dt=grasp_scene.TIMESTEP,
            frame_skip=task.config.frame_skip,
            simulated_s=task.config.horizon * dt,
        ),
    }


def _row(case: str, m: dict) -> dict:
    b = m["fields"]["attempts"]
    ours, peer = m["ours"], m["peer"]
    r_ours, r_peer = np.asarray(m["ours_out"].reward, np.float64), np.asarray(m["peer_out"]["reward"])
    s_ours, s_peer = np.asarray(m["ours_out"].success), np.asarray(m["peer_out"]["success"])
    return row(
        case,
        ours,
        f"NumPy controller + mujoco.rollout (MuJoCo C, {m['threads']} threads)",
        peer.median_s,
        peer_runs_s=list(peer.times_s),
        episodes_per_s=b / ours.median_s,
        attempts_per_s=b / ours.median_s,
        peer_attempts_per_s=b / peer.median_s,
        ours_reward_mean=float(r_ours.mean()),
        peer_reward_mean=float(r_peer.mean()),
        reward_abs_diff_max=float(np.abs(r_ours - r_peer).max()),
        success_agree=float(np.mean(s_ours == s_peer)),
        peer_finite=float(np.mean(m["peer_out"]["finite"])),
        **m["fields"],
        **({"ours_rewards": r_ours.tolist(), "peer_rewards": r_peer.tolist()} if b <= PER_ATTEMPT_MAX_B else {}),
    )


def _study(quick: bool, demos_measured: bool) -> list[dict]:
    """The study's calls per object and the estimate (module docstring)."""
    from tasks import grasp_scene
    from tasks.experiments.grasp_learning import DEMOS, TRIALS

    objects = (OBJECT,) if quick else grasp_scene.OBJECTS
    seeds = tuple(range(STUDY_SEEDS))
    rows: list[dict] = []
    trial, demo = {}, {}
    for obj in objects:
        trial[obj] = _row(
            f"study trial call: {obj} B={STUDY_BATCH} ({STUDY_SEEDS} scenes)", measure(obj, seeds, STUDY_BATCH)
        )
        rows.append(trial[obj])
        if demos_measured:
            b = DEMOS[obj] * STUDY_SEEDS
            demo[obj] = _row(f"study demonstration call: {obj} B={b} ({STUDY_SEEDS} scenes)", measure(obj, seeds, b))
            rows.append(demo[obj])
    ours_s = peer_s = compile_s = 0.0
    per_object = {}
    for obj in grasp_scene.OBJECTS:
        t = trial.get(obj, trial[OBJECT])  # --quick: the box's call stands for the others
        d_ours, d_peer, d_compile = (
            (demo[obj]["ours_s"], demo[obj]["peer_s"], demo[obj]["compile_s"])
            if obj in demo  # else D trial calls' time, as a CPU runs (its time is linear in B)
            else (DEMOS[obj] * t["ours_s"], DEMOS[obj] * t["peer_s"], t["compile_s"])
        )
        o = d_ours + TRIALS[obj] * t["ours_s"]
        ours_s += o
        peer_s += d_peer + TRIALS[obj] * t["peer_s"]
        compile_s += d_compile + t["compile_s"]
        per_object[obj] = o
    total = ours_s + compile_s
    met = total <= STUDY_TARGET_S
    n_trials = sum(TRIALS.values())
    verdict = f"{total:.0f} s {'≤' if met else '>'} {STUDY_TARGET_S:.0f} s, target {'met' if met else 'missed'}"
    case = (
        f"grasp-learning study (10 seeds × 3 objects: 3 demonstration calls + {n_trials} trial calls of "
        f"{STUDY_BATCH}): {verdict}" + (" (box times for all objects)" if quick else "")
    )
    rows.append(
        row(
            case,
            Timing(compile_s, (ours_s,)),
            "NumPy controller + mujoco.rollout, the same calls",
            peer_s,
            estimated=True,
            objects_measured=list(objects),
            demonstration_calls_measured=demos_measured,
            study_demonstrations={o: DEMOS[o] * STUDY_SEEDS for o in grasp_scene.OBJECTS},
            study_trials=dict(TRIALS),
            study_run_s=ours_s,
            study_run_s_per_object=per_object,
            study_compile_s=compile_s,
            study_total_s=total,
            target_s=STUDY_TARGET_S,
            target_met=met,
            attempts=sum((DEMOS[o] + TRIALS[o]) * STUDY_SEEDS for o in grasp_scene.OBJECTS),
            horizon=rows[0]["horizon"],
            dt=rows[0]["dt"],
            physics_dt=rows[0]["physics_dt"],
            scene="per object, seeds 0–9 (default clutter)",
        )
    )
    return rows


def run(quick: bool, sizes: tuple[int, ...] | None = None) -> list[dict]:
    platform = jax.devices()[0].platform
    batches = sizes or (QUICK_BATCHES if quick else (CPU_BATCHES if platform == "cpu" else GPU_BATCHES))
    if any(int(b) < 1 for b in batches):
        raise ValueError(f"sizes={batches!r}: allowed are batch sizes ≥ 1")
    rows = []
    for b in batches:
        if b == STUDY_BATCH:
            continue
        rows.append(_row(f"{OBJECT} B={b}", measure(OBJECT, (SCENE_SEED,), int(b))))
    if STUDY_BATCH in batches:
        rows += _study(quick, demos_measured=not quick and platform != "cpu")
    return rows


register(
    Benchmark(
        name="grasp",
        description="Grasp attempts/s (reach + preshape + close + lift, 5.22 s simulated at 2 ms) of the MJX "
        "batched rollout vs the same controller in NumPy on MuJoCo C (mujoco.rollout, all host threads), and "
        "the grasp-learning study's time estimated from them.",
        run=run,
        notes=__doc__.split("\n\n", 1)[1].strip(),
    )
)
