"""Reproduction ``grasp-learning``: Kroemer et al. (2010) Sec. 4.2.2, Fig. 12 — CGB learns 6-D grasps
executed by the reactive controller in cluttered MJX scenes.

A learning run (one seed: one clutter layout, one set of demonstrations) of one object: the D
demonstrated grasps (7 box, 10 can, 25 paddle; perturbed designed grasps,
:func:`tasks.grasp_task.perturbed_grasps`) are executed first and seed the GP (Algorithm 1's
initial points, spec §2.6), the kernel widths W are fitted on them by ML-II (the paper's "W was
optimised on them"), then T trials of CGB (55 paddle, 40 can and box): ask the best local maximum
of the merit, execute it with the reactive controller (a fresh placement and perception noise
per trial), tell the reward. All seeds of an object run side by side: the demonstrations as one
batched call, the T trials as one ``lax.scan`` whose body is ``vmap(ask)``, the batched MJX
rollout of the S attempts, ``vmap(tell)`` — in the full mode cut into scans of :data:`CHUNK`
trials with a checkpoint after each (:func:`learn`; an interrupted run resumes where it stopped).

Claims (seed Sec. 4.2.2, Fig. 12; spec §6.2, §7 item 5): low expected reward for the initial
(demonstrated) grasps, then convergence "in all of the trials", within 40 (box, can) and 55
(paddle) trials; "the watering can and box experiments converged faster than the paddle
experiments". Ablations the paper does not have: the same runs without the reactive controller
(no detractors, demonstrated preshape) and with random sampling around the demonstrations
instead of CGB.

**Chosen** (the texts are silent):

* the action is the grasp pose (p, ω) in the object frame (:mod:`mpjax.grasping.pose`), ω about
  the first designed grasp's orientation; the box: the object's bounding box inflated by 5 cm,
  and upwards by 15 cm more (p is the palm's centre, which sits ~10 cm above where the fingers
  close), |ω_i| ≤ π/2 (spec §8.1.5);
* W: ML-II (Adam, 200 steps) on each run's demonstrations, σ_a = 0.75 kept, ℓ_pos clipped to
  [0.5, 2] cm and ℓ_rot to [0.05, 0.25] rad, σ_s² fitted in [10⁻⁴, 0.1]. The spec's [P] bounds,
  [1, 10] cm and [0.1, 1] rad, were tried first (box, 10 seeds, 3 arms, MuJoCo C): ML-II on 7
  noisy demonstrations runs to the upper bounds, UCB's σ_a = 0.75 then sends every ascent a
  length scale (10 cm, 57°) away from the data, and the trials scored 0.03–0.11 on average
  against the demonstrations' 0.24. The reward's own length scale is about 1 cm and 10°
  (perturbing the designed box grasp by that much drops its success in clutter from 81 % to
  50 %: :mod:`tasks.grasp_task`), hence the narrower bounds;
* the expected reward of trial t is the GP mean μ(x*) at the chosen grasp (spec §7 item 5);
  a run converges at the first trial whose choice meets CGB's criterion μ(x*) > the merit of
  every other local maximum (:func:`mpjax.grasping.cgb.converged`), else it counts as T + 1;
* random sampling: a demonstration drawn uniformly, plus N(0, diag(W)²) (clipped to the box);
* the arms are paired: arm a's run s has seed s's clutter layout, demonstrations and per-trial
  placement and perception noise, and all A·S runs of an object step together (one MJX batch
  per trial), so the ablations cost no extra compile and no extra sequential steps.

**Engines.** The attempts run in MJX (the batched rollout, a learning run one ``lax.scan`` per
chunk) or on MuJoCo C (:mod:`tasks.grasp_mujoco`: the same controller ported to NumPy, the same
scene on ``mujoco.rollout``; the trials a host loop around the same jitted ask and tell). The
study's calls are small (one attempt per run: 10–30), where MuJoCo C on a CPU is 20–50× faster
than MJX on the same CPU (BENCHMARKS.md, ``grasp``); so the default is MJX on an accelerator and
MuJoCo C on a CPU (``MPJAX_GRASP_ENGINE`` overrides). The two engines' contacts differ (float32
vs float64, MJX's convex colliders vs MuJoCo C's): the same attempt agrees in 9 of 10 successes
and in reward to 1e-3 where both succeed alike (the benchmark's B = 10 call).

``--quick``: the box, 2 seeds, 4 trials (plus its 7 demonstrations), CGB only; full: the three
objects, 10 seeds each (``--trials N`` seeds), the paper's trial counts, CGB and both ablations.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from mpjax.grasping import cgb, controller, pose
from mpjax.host import runloop
from mpjax.host.bench import commit
from mpjax.host.claims import AtMost, ClaimSpec, Holds, Ordering, evaluate, table
from mpjax.host.report import Report
from mpjax.regression import gp as gp_lib
from tasks import grasp_scene, grasp_task
from tasks.experiments import Experiment, ExperimentArgs, RunsPath, register
from tasks.experiments._ch8 import run_id

NAME = "grasp-learning"
DEMOS = {"box": 7, "can": 10, "paddle": 25}  # seed Sec. 4.2.1
TRIALS = {"box": 40, "can": 40, "paddle": 55}
PAPER_RUNS = {"paddle": 3, "can": 2, "box": 2}
# object bounding boxes in the object frame (low, high), from tasks.grasp_scene's shapes
BOUNDS = {
    "box": ((-0.05, -0.035, -0.025), (0.05, 0.035, 0.025)),
    "can": ((-0.05, -0.05, -0.05), (0.128, 0.05, 0.106)),
    "paddle": ((-0.075, -0.075, -0.013), (0.183, 0.075, 0.013)),
}
INFLATE, ABOVE = 0.05, 0.15
POS_LENGTH, ROT_LENGTH = (0.005, 0.02), (0.05, 0.25)  # m, rad (module docstring)

CLAIMS = table(
    ClaimSpec(
        "fig12-low-start",
        "expected reward of the demonstrated grasps is low (mean reward of the demonstrations, all objects)",
        "low",
        AtMost(0.5),
        ours=("all", "demo_reward"),
    ),
    ClaimSpec(
        "fig12-converge-all",
        "every run converges within its trials (40 box and can, 55 paddle): share of runs",
        "all runs",
        Holds(AtMost(0.0)),
        ours=lambda r: 1.0 - r["all"]["converged_share"],
        shown=lambda r: f"{r['all']['converged_share']:.0%} of {r['all']['runs']} runs converged",
    ),
    ClaimSpec(
        "fig12-can-box-faster",
        "can and box converge faster than the paddle (mean convergence trial)",
        "paddle slowest",
        Ordering(("paddle", ("can", "box")), fmt=".1f"),
        # an object not run (--quick runs the box only) is NaN: the ordering then fails, as it should
        ours=lambda r: {
            k: r["objects"].get(k, {}).get("converge_trial_mean", float("nan")) for k in grasp_scene.OBJECTS
        },
    ),
)


def _box(obj: str) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = (np.asarray(b, float) for b in BOUNDS[obj])
    lo, hi = lo - INFLATE, hi + INFLATE
    hi[2] += ABOVE
    return pose.pose_bounds(lo, hi)


def _actions(positions, rotations, reference, low, high) -> np.ndarray:
    acts = np.stack(
        [np.asarray(pose.pose_to_action(p, r, reference)) for p, r in zip(positions, rotations, strict=True)]
    )
    return np.clip(acts, low + 1e-6, high - 1e-6)


@dataclasses.dataclass
class _Setup:
    obj: str
    config: controller.ControllerConfig
    policy: controller.ReactiveGrasp
    params: controller.ControllerParams
    scenes: list  # the S scenes
    runs: tuple  # (task, task_axes, scene_edgels) of the R runs, one attempt each
    demos: tuple  # the same for the D·R demonstration attempts (demonstration-major)
    runs_which: np.ndarray  # (R,) each run's scene
    demos_which: np.ndarray  # (D·R,)
    reference: np.ndarray
    low: np.ndarray
    high: np.ndarray


ARMS = ("cgb", "random", "no_reactive")  # the learner and the two ablations (module docstring)
RUNS = RunsPath(NAME)  # under runs_root(): runs/reproduce, or the --out of `mpjax reproduce`
ENGINES, default_engine = grasp_task.ENGINES, grasp_task.default_engine
CHUNK = 5  # trials per compiled scan between checkpoints in the full mode (divides 40 and 55)


def _setup(obj: str, n_seeds: int, seed: int, n_arms: int = 1) -> _Setup:
    """The scenes of S seeds, each used by every arm: run r = a·S + s is arm a in scene s."""
    scenes = [grasp_scene.make_scene(obj, seed=seed * 1000 + s) for s in range(n_seeds)]
    config = grasp_task.controller_config(scenes[0])
    which = np.tile(np.arange(n_seeds), n_arms)
    low, high = _box(obj)
    return _Setup(
        obj=obj,
        config=config,
        policy=controller.ReactiveGrasp(config),
        params=grasp_task.default_params(config),
        scenes=scenes,
        runs=grasp_task.scene_batch(scenes, config, which),
        demos=grasp_task.scene_batch(scenes, config, np.tile(which, DEMOS[obj])),
        runs_which=which,
        demos_which=np.tile(which, DEMOS[obj]),
        reference=grasp_task.designed_grasp(obj, 0)[1],
        low=low,
        high=high,
    )


def _mujoco_attempt_fn(st: _Setup, peer, batch_of: tuple, which: np.ndarray):
    """The same as :func:`_attempt_fn` on MuJoCo C (:class:`tasks.grasp_mujoco.MujocoPeer`; host
    code, not traceable): the same keys give the same placement and perception noise."""
    ref = jnp.asarray(st.reference, jnp.float32)
    to_pose = jax.jit(jax.vmap(lambda a: pose.action_to_pose(a, ref)))
    scene_edgels = batch_of[2]

    def attempt(keys, actions, reactive):
        pos, rot = to_pose(actions)
        batch = grasp_task.attempts(scene_edgels, pos, rot, reactive)
        return jnp.asarray(peer.run(keys, batch, which)["reward"], jnp.float32)

    return attempt


def _attempt_fn(st: _Setup, batch_of: tuple):
    """(keys (B,), actions (B, 6), reactive (B,)) → rewards (B,): one attempt per scene of
    ``batch_of`` (``st.runs`` or ``st.demos``; traceable)."""
    ref = jnp.asarray(st.reference, jnp.float32)
    task, task_axes, scene_edgels = batch_of

    def attempt(keys, actions, reactive):
        pos, rot = jax.vmap(lambda a: pose.action_to_pose(a, ref))(actions)
        batch = grasp_task.attempts(scene_edgels, pos, rot, reactive)
        out, _ = grasp_task.run(keys, task, st.policy, st.params, batch, task_axes=task_axes)
        return out.reward

    return attempt


def _fit_widths(st: _Setup, x: np.ndarray, y: np.ndarray) -> gp_lib.Params:
    """ML-II widths on each run's demonstrations, x (R, D, 6), y (R, D): one compiled fit vmapped
    over the runs (module docstring); the GP parameters batched (R, …)."""
    cfg = cgb.Config(n_dims=6, capacity=x.shape[1])
    base = cgb.default_params(
        cfg, st.low, st.high, lengthscale=np.r_[np.full(3, 0.03), np.full(3, 0.35)], noise_var=0.01
    )
    fit_cfg = gp_lib.FitConfig(
        steps=200, fit_signal_var=False, lengthscale_bounds=(POS_LENGTH[0], ROT_LENGTH[1]), noise_var_bounds=(1e-4, 0.1)
    )

    def one(xs, ys):
        return gp_lib.fit(cfg.gp, fit_cfg, gp_lib.condition(cfg.gp, base.gp, xs, ys))[0].params

    fitted = jax.jit(jax.vmap(one))(jnp.asarray(x, jnp.float32), jnp.asarray(y, jnp.float32))
    ls = np.asarray(fitted.lengthscale)
    ls = np.concatenate([np.clip(ls[:, :3], *POS_LENGTH), np.clip(ls[:, 3:], *ROT_LENGTH)], axis=1)
    return dataclasses.replace(fitted, lengthscale=jnp.asarray(ls, jnp.float32))


def learn(
    obj: str,
    n_seeds: int,
    n_trials: int,
    seed: int,
    arms: tuple[str, ...] = ("cgb",),
    chunk: int | None = None,
    run_dir: Path | None = None,
    engine: str | None = None,
) -> dict:
    """S = ``n_seeds`` learning runs of one object for each of ``arms`` (⊂ :data:`ARMS`), all
    R = A·S runs side by side (module docstring): arm a's run s uses scene s and the demonstrations
    of seed s, so the arms are paired.

    The work is a :func:`mpjax.host.runloop.run` of 1 + ⌈T / chunk⌉ iterations, checkpointed after
    each (``run_dir``, default ``runs/reproduce/grasp-learning/<object>/<code id>``; the same call
    resumes an interrupted run): iteration 0 executes the D·R demonstrations in one MJX batch,
    fits W and seeds the GPs; each later one is one ``lax.scan`` over ``chunk`` trials (default:
    all T, one scan) whose body is ``vmap(ask)``, the batched MJX rollout of the R attempts,
    ``vmap(tell)``. Trial t's keys depend on t alone, so the chunking does not change the result.
    ``engine``: ``"mjx"`` (as above) or ``"mujoco"`` (the attempts on MuJoCo C, a host loop over
    the trials around the same jitted ask and tell); default :func:`default_engine`.

    Returns a dict: per arm a dict of NumPy arrays ``demo_reward`` (S, D), ``reward`` (S, T)
    obtained, ``expected`` (S, T) μ(x*), ``converged`` (S, T) bool, ``actions`` (S, T, 6),
    ``lengthscale`` (S, 6); and the timings ``demo_s``, ``learn_s`` (of this call's iterations).
    """
    unknown = [a for a in arms if a not in ARMS]
    if not arms or unknown:
        raise ValueError(f"arms={arms!r}: allowed is a non-empty subset of {ARMS}")
    engine = default_engine() if engine is None else engine
    if engine not in ENGINES:
        raise ValueError(f"engine={engine!r}: allowed are {', '.join(ENGINES)}")
    chunk = n_trials if chunk is None else min(chunk, n_trials)
    if chunk < 1:
        raise ValueError(f"chunk={chunk!r}: allowed is an integer ≥ 1")
    n_arms, n_demo = len(arms), DEMOS[obj]
    n_runs = n_arms * n_seeds
    st = _setup(obj, n_seeds, seed, n_arms)
    demos = []
    for s in range(n_seeds):
        p, r, _ = grasp_task.perturbed_grasps(seed * 1000 + s, obj, n_demo)
        demos.append(_actions(p, r, st.reference, st.low, st.high))
    demos = np.tile(np.stack(demos), (n_arms, 1, 1))  # (R, D, 6)
    reactive = jnp.asarray(np.repeat([0.0 if a == "no_reactive" else 1.0 for a in arms], n_seeds), jnp.float32)
    is_random = jnp.asarray(np.repeat([a == "random" for a in arms], n_seeds))
    key = jax.random.PRNGKey(seed)
    capacity = n_demo + n_trials
    cfg = cgb.Config(n_dims=6, capacity=capacity)
    low, high = jnp.asarray(st.low, jnp.float32), jnp.asarray(st.high, jnp.float32)
    demos_j = jnp.asarray(demos, jnp.float32)
    base = cgb.default_params(cfg, st.low, st.high)

    def run_keys(k, copies: int = 1):  # the same noise for every arm's run s (paired)
        return jnp.tile(jax.random.split(k, n_seeds), (n_arms * copies, 1))

    def stack(tree):
        return jax.tree.map(lambda x: jnp.broadcast_to(x, (n_runs, *jnp.shape(x))), tree)

    # the learner state: GPs and outputs (the template of a restore; iteration 0 fills it)
    state0 = {
        "params": stack(base),
        "cgb": jax.vmap(lambda x: cgb.init(cfg, base, x, jnp.zeros((n_demo,))))(demos_j),
        "demo_reward": np.zeros((n_runs, n_demo), np.float32),
        "reward": np.zeros((n_runs, n_trials), np.float32),
        "expected": np.zeros((n_runs, n_trials), np.float32),
        "converged": np.zeros((n_runs, n_trials), bool),
        "actions": np.zeros((n_runs, n_trials, 6), np.float32),
        "done": np.asarray(-1, np.int32),  # −1: demonstrations pending; else trials done
    }
    if engine == "mjx":
        demo_attempt = jax.jit(_attempt_fn(st, st.demos))
        run_attempt = _attempt_fn(st, st.runs)
    else:
        from tasks.grasp_mujoco import MujocoPeer

        peer = MujocoPeer(st.scenes, st.config, st.params)
        demo_attempt = _mujoco_attempt_fn(st, peer, st.demos, st.demos_which)
        run_attempt = _mujoco_attempt_fn(st, peer, st.runs, st.runs_which)

    def propose(params_b, states, t):
        """Trial t's actions (R, 6), μ(x*), the convergence flags and the attempts' key."""
        k = jax.random.fold_in(key, 10_000 + t)
        k_ask, k_run, k_pick, k_noise = jax.random.split(k, 4)
        actions, info = jax.vmap(lambda p, s: cgb.ask(k_ask, cfg, p, s))(params_b, states)
        # the random arm: a demonstration drawn uniformly plus N(0, diag(W)²), clipped to the box
        pick = jax.random.randint(k_pick, (n_runs,), 0, n_demo)
        noise = jax.random.normal(k_noise, (n_runs, 6)) * params_b.gp.lengthscale
        sampled = jnp.clip(demos_j[jnp.arange(n_runs), pick] + noise, low, high)
        actions = jnp.where(is_random[:, None], sampled, actions)
        return actions, info["mean"], info["converged"] & ~is_random, run_keys(k_run)

    def update(params_b, states, actions, rewards):
        return jax.vmap(lambda p, s, a, r: cgb.tell(cfg, p, s, a, r))(params_b, states, actions, rewards)

    def body(carry, t):
        params_b, states = carry
        actions, mean, conv, keys = propose(params_b, states, t)
        rewards = run_attempt(keys, actions, reactive)
        return (params_b, update(params_b, states, actions, rewards)), (rewards, mean, conv, actions)

    if engine == "mjx":
        trials = jax.jit(lambda params_b, states, ts: jax.lax.scan(body, (params_b, states), ts))
    else:  # the same trials with the physics on the host: a loop around the jitted ask and tell
        propose_j, update_j = jax.jit(propose), jax.jit(update)

        def trials(params_b, states, ts):
            outs = []
            for t in np.asarray(ts):
                actions, mean, conv, keys = propose_j(params_b, states, jnp.asarray(t))
                rewards = run_attempt(keys, actions, reactive)
                states = update_j(params_b, states, actions, rewards)
                outs.append((rewards, mean, conv, actions))
            return (params_b, states), tuple(jnp.stack(x) for x in zip(*outs, strict=True))

    times = {"demo_s": 0.0, "learn_s": 0.0}

    def step(state, _key):
        t0 = time.perf_counter()
        new = dict(state)
        if int(state["done"]) < 0:
            # the D·R demonstrations in one batch (demonstration-major, like st.demos' scenes)
            keys = jnp.concatenate([run_keys(jax.random.fold_in(key, d)) for d in range(n_demo)])
            acts = jnp.concatenate([demos_j[:, d] for d in range(n_demo)])
            out = demo_attempt(keys, acts, jnp.tile(reactive, n_demo))
            demo_reward = np.asarray(out).reshape(n_demo, n_runs).T
            gp = _fit_widths(st, demos, demo_reward)
            params = dataclasses.replace(stack(base), gp=gp)
            new["params"] = params
            new["cgb"] = jax.vmap(lambda p, x, y: cgb.init(cfg, p, x, y))(params, demos_j, jnp.asarray(demo_reward))
            new["demo_reward"] = demo_reward
            new["done"] = np.asarray(0, np.int32)
            times["demo_s"] += time.perf_counter() - t0
            return new, {"demo_reward": float(demo_reward.mean())}
        i = int(state["done"])
        n = min(chunk, n_trials - i)
        (_, states), (rewards, expected, conv, actions) = trials(state["params"], state["cgb"], jnp.arange(i, i + n))
        new["cgb"] = states
        for name, v in (("reward", rewards), ("expected", expected), ("converged", conv)):
            arr = np.array(state[name])
            arr[:, i : i + n] = np.asarray(v).T
            new[name] = arr
        acts_all = np.array(state["actions"])
        acts_all[:, i : i + n] = np.asarray(actions).transpose(1, 0, 2)
        new["actions"] = acts_all
        new["done"] = np.asarray(i + n, np.int32)
        times["learn_s"] += time.perf_counter() - t0
        return new, {"trial": i, "reward": float(np.asarray(rewards).mean())}

    run_config = {
        "object": obj,
        "seeds": n_seeds,
        "trials": n_trials,
        "seed": seed,
        "arms": list(arms),
        "chunk": chunk,
        "engine": engine,
        "commit": commit(),
    }
    options = runloop.RunOptions(
        run_dir=run_dir or RUNS / obj / engine / run_id(),
        iterations=1 + -(-n_trials // chunk),
        checkpoint_every=1,
        resume=True,
        progress=False,
        cost_key=None,
        steps_key=None,
    )
    result = runloop.run(key, step, state0, options, config=run_config)
    state = result.state
    full = {
        "demo_reward": np.asarray(state["demo_reward"]),
        "reward": np.asarray(state["reward"]),
        "expected": np.asarray(state["expected"]),
        "converged": np.asarray(state["converged"]),
        "actions": np.asarray(state["actions"]),
        "lengthscale": np.asarray(state["params"].gp.lengthscale),
    }
    if engine == "mujoco":
        peer.close()
    out: dict = dict(times, engine=engine)
    for a, arm in enumerate(arms):
        out[arm] = {k: v[a * n_seeds : (a + 1) * n_seeds] for k, v in full.items()}
    return out


def _first(flags: np.ndarray) -> np.ndarray:
    """Per run, the 1-based first trial where ``flags`` holds, else T + 1."""
    t = flags.shape[1]
    return np.where(flags.any(axis=1), flags.argmax(axis=1) + 1, t + 1)


def run(args: ExperimentArgs) -> Report:
    quick = args.quick
    objects = ("box",) if quick else ("box", "can", "paddle")
    arms = ("cgb",) if quick else ARMS
    n_seeds = args.trials or (2 if quick else 10)
    data: dict = {
        "objects": {},
        "device": jax.devices()[0].device_kind,
        "seeds": n_seeds,
        "arms": list(arms),
        "engine": default_engine(),
    }
    curves = {}
    for obj in objects:
        n_trials = 4 if quick else TRIALS[obj]
        out = learn(obj, n_seeds, n_trials, args.seed, arms, chunk=None if quick else CHUNK)
        main = out["cgb"]
        conv = _first(main["converged"])
        d = {
            "trials": n_trials,
            "demos": DEMOS[obj],
            "demo_reward": float(main["demo_reward"].mean()),
            "demo_success": float(np.mean(main["demo_reward"] > 0)),
            "final_reward": float(main["reward"][:, -min(5, n_trials) :].mean()),
            "mean_reward": float(main["reward"].mean()),
            "expected_first": float(np.nanmean(main["expected"][:, 0])),
            "expected_last": float(np.nanmean(main["expected"][:, -1])),
            "converge_trial_mean": float(conv.mean()),
            "converged_share": float(np.mean(conv <= n_trials)),
            "lengthscale_mean": main["lengthscale"].mean(axis=0).tolist(),
            "wall_s": out["demo_s"] + out["learn_s"],
            "demo_s": out["demo_s"],
            "learn_s": out["learn_s"],
        }
        for arm in arms[1:]:
            ab = out[arm]
            d[f"{arm}_demo_reward"] = float(ab["demo_reward"].mean())
            d[f"{arm}_final_reward"] = float(ab["reward"][:, -min(5, n_trials) :].mean())
            d[f"{arm}_mean_reward"] = float(ab["reward"].mean())
        data["objects"][obj] = d
        curves[obj] = out
    per = data["objects"].values()
    runs = len(per) * n_seeds
    data["all"] = {
        "runs": runs,
        "demo_reward": float(np.mean([d["demo_reward"] for d in per])),
        "converged_share": float(np.mean([d["converged_share"] for d in per])),
    }
    return Report(
        experiment=NAME,
        quick=quick,
        claims=evaluate(CLAIMS, data),
        summary_md=_summary(data, quick),
        figures={"fig12_expected_reward": _figure(curves, arms)},
        data=data,
    )


def _summary(data: dict, quick: bool) -> str:
    lines = [
        f"Mode `{'quick' if quick else 'full'}`: {data['seeds']} runs per object and arm on {data['device']}"
        f" (physics: {data['engine']})"
        f" (arms: {', '.join(data['arms'])}; the paper ran {', '.join(f'{k} {v}' for k, v in PAPER_RUNS.items())}).",
        "",
        "| object | demos | trials | demo reward (share > 0) | final reward (last 5) | mean reward "
        "| mean μ(x*) first → last | converged | mean convergence trial | wall (s) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for obj, d in data["objects"].items():
        lines.append(
            f"| {obj} | {d['demos']} | {d['trials']} | {d['demo_reward']:.2f} ({d['demo_success']:.0%}) "
            f"| {d['final_reward']:.2f} | {d['mean_reward']:.2f} "
            f"| {d['expected_first']:.2f} → {d['expected_last']:.2f} | {d['converged_share']:.0%} "
            f"| {d['converge_trial_mean']:.1f} | {d['wall_s']:.0f} |"
        )
    ablations = [a for a in data["arms"] if a != "cgb"]
    if ablations:
        lines += [
            "",
            "Ablations the paper does not have (same scenes, demonstrations and noise as CGB's runs):",
            "",
            "| object | arm | demo reward | final reward (last 5) | mean reward | CGB's mean reward |",
            "|---|---|---|---|---|---|",
        ]
        names = {
            "random": "random sampling around the demonstrations",
            "no_reactive": "CGB without the reactive controller",
        }
        for obj, d in data["objects"].items():
            for arm in ablations:
                lines.append(
                    f"| {obj} | {names[arm]} | {d[f'{arm}_demo_reward']:.2f} | {d[f'{arm}_final_reward']:.2f} "
                    f"| {d[f'{arm}_mean_reward']:.2f} | {d['mean_reward']:.2f} |"
                )
    return "\n".join(lines)


def _figure(curves: dict, arms: tuple[str, ...]):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(curves), figsize=(4.2 * len(curves), 3.4), squeeze=False, sharey=True)
    styles = {"cgb": ("-", "CGB"), "random": ("--", "random around demos"), "no_reactive": (":", "CGB, no reactive")}
    for ax, (obj, out) in zip(axes[0], curves.items(), strict=True):
        for k, arm in enumerate(arms):
            r = out[arm]["reward"]
            t = np.arange(1, r.shape[1] + 1)
            m, se = r.mean(axis=0), r.std(axis=0) / np.sqrt(r.shape[0])
            style, label = styles[arm]
            ax.plot(t, m, style, color=f"C{k}", label=f"{label}: obtained")
            ax.fill_between(t, m - se, m + se, color=f"C{k}", alpha=0.15)
            if arm != "random":
                ax.plot(
                    t,
                    np.nanmean(out[arm]["expected"], axis=0),
                    style,
                    color=f"C{k}",
                    lw=2.5,
                    alpha=0.6,
                    label=f"{label}: μ(x*)",
                )
        ax.set(xlabel="trial (after the demonstrations)", title=obj, ylim=(0, 1))
        ax.legend(fontsize=6)
    axes[0][0].set_ylabel("reward (mean ± s.e. over runs)")
    fig.suptitle("expected and obtained reward throughout the experiment (Fig. 12)", fontsize=9)
    fig.tight_layout()
    return fig


register(
    Experiment(
        name=NAME,
        description="CGB learns 6-D grasps executed by the reactive controller in MJX clutter (Fig. 12)",
        run=run,
        source="Kroemer et al. 2010 Sec. 4.2.2, Fig. 12",
    )
)
