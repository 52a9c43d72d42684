"""Reproduction ``mt-rl``: thesis Ch. 7 — learning to sequence motion templates (SMDP-FQI with optimized LAWER).

Parts (each also registered on its own):

* ``mt-swingup`` — §7.8.1, Figs. 7.1–7.3: the 1-link pendulum swing-up with the templates m0–m5 of
  Table 7.1, c₂ ∈ {0.005, 0.025, 0.075}, MT-Gauss and MT-Tree against flat LAWER (τ = 4, 50 ms; the
  Ch. 4 implementation, ``tasks/experiments/lawer.py``); learned torque profiles decomposed into
  templates.
* ``mt-sweep`` — Fig. 7.3 (c₂ = 0.025): λ for MT-Gauss and MT-Tree, n_min for MT-Tree.
* ``mt-swingup2`` — §7.8.2, Figs. 7.4/7.5a: the 2-link swing-up (``double-pendulum-swingup``), the
  same templates with a height and offset per joint, MT-Tree against flat LAWER.
* ``mt-balance2`` — §7.8.3, Figs. 7.5b/7.6: 2-link push recovery (``balance-2link`` with the Ch. 7
  reward), m0 (hold upright) or m1 → m0 (set-point, then hold), pushes F ∈ {10, 15, 20, 25} N·s.
  ``--backend mjx`` runs it on ``balance-2link-mjx`` (MJX integrates the same equations and applies
  the push itself; the learner, the rewards and the claims are the analytic run's).

Settings (thesis §7.8): β = 0.2, λ = 0.025, η = 1, η_exp = 20 (1-link) / 25 (2-link), N_opt = 1000,
M_opt = 100, Gaussian D = diag(30, 3) (m2/m4: diag(30, 3, 1), the u_t extension), trees n_min = 7
(1-link) / 8 (2-link), M = 80 (K: module docstring of :mod:`mpjax.value.tree_kernels`), L = 50
episodes per collection (+ 1 greedy), balancing 20 per push per collection.

**Chosen** (the texts are silent; spec part 3 §5 A3–A8):

* Tasks: the Ch. 4 pendulum (c₁ = 1, |u| ≤ 5 N·m, 50 ms; its docstring), the double pendulum of
  ``tasks/double_pendulum.py``, ``balance-2link`` with ``reward="ch7"`` (its docstring: c₁ = 10,
  c₂ = 10⁻³ on the 10 ms grid, −10 000 for a fall). Episodes of the swing-ups last the tasks' 150
  steps (7.5 s; m5 runs until then), the balancing episodes 5 s; the templates run on the tasks'
  control grids.
* The return reported is the undiscounted sum of the rewards of one greedy episode (exploration-
  free: the template of largest V, the policy mean) from the fixed start, as for flat LAWER; the
  thesis' "average reward" has no stated unit, so the absolute numbers are compared as printed and
  the MT/flat ratio beside them.
* Initial parameter policies ("set intuitively … by no means optimal"): means and stds below
  (:data:`SWINGUP`), parameter boxes from the templates' meaning (durations 0.05–2 s, heights within
  the torque limit, slopes 0.05–3 (rise) / 0.1–6 (fall), balancer gains 0–60 / 0–20).
* Template selection temperature T = 5 (reward units; the swing-up's V spans ≈ 10²); FQI
  iterations per cycle L = 12 (a swing-up takes 5–9 decisions: L carries the final reward back to
  the first one); cycles per trial (full 20, quick 5). Template durations ≥ 0.1 s and K = 75
  segments, so that the segment limit never ends an episode before its 150 steps (with 0.05 s and
  K = 12 the learner found sequences of 12 minimal templates: the episode, and its costs, ended
  after 1.8 s — an artefact of the limit, not a swing-up).
* The flat-LAWER baseline is the Ch. 4 set-up (5 + 5 episodes per cycle from the bottom and from
  random starts, L = 150); it is plotted against its episodes.
* The claims are judged on trial means of the best greedy return over the cycles ("maximum
  average reward", §7.9); "flat ahead early": flat LAWER's greedy return after ≈ 50 episodes above
  MT's after its first collection; "tree more sample-efficient": the tree kernel's mean greedy return
  over the cycles above the Gaussian's; "fewer swings as c₂ grows": the number of peak templates
  (m1–m4) of the final greedy sequence, trial mean, non-increasing in c₂ and fewer at 0.075 than at
  0.005.

Which choices the claims are sensitive to (measured in session 7): the segment limit and the
shortest duration (with K = 12 and 0.05 s the learner ended episodes early through the limit: its
greedy "return" covered 1.8 s); the terminal rule at artificial episode ends (a 0 bootstrap there
rewards ending early); the reward's scale (c₁ = 1 per 50 ms step: the thesis' absolute numbers are
not comparable, the MT/flat ratio is); the reading of "maximum average reward" (trial mean of each
trial's best; the greedy curves swing by up to 300 between cycles, so the max of the mean curve is
lower for both methods); the kernel budget in quick mode (20 trees on 256 samples per template make
MT-Tree far worse than MT-Gauss there). λ is not (Fig. 7.3: within 1 % over [0.005, 0.1]).

Budgets: full mode is a GPU run (``scripts/gpu_bench.sh reproduce=mt-swingup:555``; MT-Gauss and flat
LAWER took 135 s on an H100 for the 1-link part, 115 s for the 2-link part). MT-Tree's cost is on the
host: scikit-learn fits 80 small trees per template every M_opt = 500 steps, and its per-tree Python
overhead holds the GIL (≈ 8 s of host time per trial-cycle, 55 s a cycle on 2 CPU cores with the
optimisation steps), so the full mode runs MT-Tree with 2 trials × 10 cycles on the 1-link task only.
Its trials can run on the CPU beforehand (``learn`` is resumable per trial group; run directories are
named by the code id, ``MPJAX_COMMIT`` on both machines) and be carried to the device run.
``--quick`` runs each part in about 3 min or less on 2 CPU cores (few cycles, small buffers,
N_opt = 200, 20 trees, one MT-Tree trial; measured on the quiet 2-core CPU: mt-swingup 145 s (194 s
with two MT-Tree trials), mt-swingup2 153 s, mt-balance2 60 s), most of it compilation.

Why the 2-link swing-up misses (full, H100, 7fa5b14: MT-Gauss −859, flat −1002, thesis −15.6 / −28.7):
the library can swing the arm up — CMA-ES over the parameters of the fixed sequence m0 m3 m4 m5
inside the learner's boxes reaches −298 (best of 4 seeds × 19 200 episodes; the seeds' bests spread
from −298 to −516; ``scripts/mt_template_optimum.py``, ``results/reproduce/mt-swingup2/template-optimum.json``),
and free open-loop torques −242 (``tasks/double_pendulum.py``). Even that search is seed-dependent
(the region is narrow: with torque limits of 0.51 of the gravity torques, our choice where the text
gives none, a swing-up needs a well-timed swing out and back), and the learner's 1020 episodes
(trial-mean greedy return between −1320 and −1060 over the 20 cycles) do not find it. Not measured:
larger torque limits, and MT-Tree in full (the thesis' kernel there).
"""

from __future__ import annotations

import dataclasses
import itertools
import time
from collections.abc import Callable, Iterable

import jax
import jax.numpy as jnp
import numpy as np

from mpjax import sim
from mpjax.host import runloop
from mpjax.host.bench import commit
from mpjax.host.claims import AtMost, ClaimSpec, Holds, Ordering, Within, evaluate, table
from mpjax.host.report import Report
from mpjax.primitives import motion_templates as mt
from mpjax.primitives import smdp
from mpjax.value import mt_fqi
from tasks import base, registry
from tasks.experiments import (
    BACKENDS,
    Experiment,
    ExperimentArgs,
    RunsPath,
    check_parts,
    on_backend,
    register,
    twin_name,
)
from tasks.experiments import lawer as ch4
from tasks.experiments._ch8 import run_id

NAME = "mt-rl"
PARTS = ("mt-swingup", "mt-sweep", "mt-swingup2", "mt-balance2")
MJX_PARTS = ("mt-balance2",)  # the double pendulum and the swing-up setting have none in this study
RUNS = RunsPath(NAME)  # under runs_root(): runs/reproduce, or the --out of `mpjax reproduce`
C2S = (0.005, 0.025, 0.075)
PAPER = {"swingup-0.075": (-38.5, -48.6), "swingup2": (-15.6, -28.7)}  # (MT, flat), thesis §7.9
FORCES = (10.0, 15.0, 20.0, 25.0)
TEMPERATURE = 5.0
# Durations of the swing-up templates are ≥ MIN_D = 0.1 s (2 control steps), so K = 75 segments cover
# the 150-step episode: the executor's segment limit can never end an episode early (an early end
# would cut the evaluation's return, and rewards are ≤ 0).
MIN_D = 0.1
SWINGUP_SEGMENTS = 75


@dataclasses.dataclass(frozen=True)
class Setting:
    """One Ch. 7 task with its template library and the learner's constants."""

    key: str
    task: str
    library: mt.TemplateLibrary
    state_metric: tuple  # (P, ds)
    init_mean: tuple
    init_std: tuple
    low: tuple
    high: tuple
    eta_exp: float
    n_min: int
    max_segments: int
    task_overrides: tuple = ()

    def params(self, lam: float = 0.025, dtype=jnp.float32) -> mt_fqi.Params:
        return mt_fqi.default_params(
            self.library,
            self.state_metric,
            self.init_mean,
            self.init_std,
            self.low,
            self.high,
            lam=lam,
            eta_exp=self.eta_exp,
            temperature=TEMPERATURE,
            dtype=dtype,
        )

    def make_task(self, **overrides):
        return registry.make(self.task, start="bottom", **dict(self.task_overrides), **overrides)


def _swingup_setting() -> Setting:
    # m0 [a, o, d], m1 [a, o, d], m2 [o, d], m3 [a, o, d], m4 [o, d], m5 [k1, k2]
    peak = ((4.0, 1.0, 0.4), (1.5, 1.0, 0.2), (0.0, 0.05, MIN_D), (5.0, 3.0, 2.0))
    first = ((4.0, 3.0, 0.5), (1.5, 1.0, 0.2), (0.0, 0.1, MIN_D), (5.0, 6.0, 2.0))
    fall = ((3.0, 0.4), (1.0, 0.2), (0.1, MIN_D), (6.0, 2.0))
    bal = ((30.0, 8.0), (10.0, 3.0), (0.0, 0.0), (60.0, 20.0))
    rows = (first, peak, fall, peak, fall, bal)
    plain, ext = (30.0, 3.0, 0.0), (30.0, 3.0, 1.0)  # m2/m4 read u_t (thesis §7.8.1)
    return Setting(
        key="swingup",
        task="pendulum-swingup",
        library=mt.torque_templates(),
        state_metric=(plain, plain, ext, plain, ext, plain),
        init_mean=tuple(r[0] for r in rows),
        init_std=tuple(r[1] for r in rows),
        low=tuple(r[2] for r in rows),
        high=tuple(r[3] for r in rows),
        eta_exp=20.0,
        n_min=7,
        max_segments=SWINGUP_SEGMENTS,
    )


SWINGUP = _swingup_setting()


def _swingup2_setting() -> Setting:
    """The 2-link library (§7.8.2): m0, m1, m3 [a₁, a₂, o₁, o₂, d], m2, m4 [o₁, o₂, d], m5 [K1, K2]
    (8 gains); extended state [q₁, q₂, q̇₁, q̇₂, u₁, u₂]. Heights: shoulder 0–10 N·m (its limit), elbow
    ±2.5 (its sign relative to the shoulder's is free); m5's mean the LQR of the upright
    linearisation (Q = diag(10, 10, 1, 1), R = I), box ±4× its largest gain."""
    from tasks import double_pendulum

    task = registry.make("double-pendulum-swingup")
    k = lqr_gain(task, torque_weight=(1.0, 1.0))
    gains = np.concatenate([k[:, :2].reshape(-1), k[:, 2:].reshape(-1)])
    top = 4.0 * float(np.max(np.abs(gains)))
    peak = (
        (6.0, 0.0, 1.0, 1.0, 0.4),
        (2.0, 1.0, 1.0, 1.0, 0.2),
        (0.0, -2.5, 0.05, 0.05, MIN_D),
        (10.0, 2.5, 3.0, 3.0, 2.0),
    )
    first = (
        (6.0, 0.0, 3.0, 3.0, 0.5),
        (2.0, 1.0, 1.0, 1.0, 0.2),
        (0.0, -2.5, 0.1, 0.1, MIN_D),
        (10.0, 2.5, 6.0, 6.0, 2.0),
    )
    fall = ((3.0, 3.0, 0.4), (1.0, 1.0, 0.2), (0.1, 0.1, MIN_D), (6.0, 6.0, 2.0))
    bal = (tuple(gains), tuple(0.3 * np.abs(gains) + 1.0), tuple(np.full(8, -top)), tuple(np.full(8, top)))
    rows = (first, peak, fall, peak, fall, bal)
    d = double_pendulum.FLAT_LAWER_METRIC
    plain, ext = (*d, 0.0, 0.0), (*d, 0.25, 4.0)  # u_t bandwidths 2 and 0.5 N·m (m2/m4)
    return Setting(
        key="swingup2",
        task="double-pendulum-swingup",
        library=mt.torque_templates(mt.TorqueTemplateConfig(n_joints=2)),
        state_metric=(plain, plain, ext, plain, ext, plain),
        init_mean=tuple(r[0] for r in rows),
        init_std=tuple(r[1] for r in rows),
        low=tuple(r[2] for r in rows),
        high=tuple(r[3] for r in rows),
        eta_exp=25.0,
        n_min=8,
        max_segments=SWINGUP_SEGMENTS,
    )


def flat_swingup2() -> ch4.Setting:
    """Flat LAWER on the 2-link swing-up (§7.8.2: D = diag(6.36, 2.38, 3.18, 1.06), τ = 4; D_A chosen:
    the 1-link's 2 per (5 N·m)², scaled to each joint's range: (0.5, 8))."""
    from tasks import double_pendulum

    return ch4.Setting(
        "double-pendulum",
        "double-pendulum-swingup",
        150,
        double_pendulum.FLAT_LAWER_METRIC,
        (0.5, 8.0),
        6,
        5,
        (5, 5),
        150,
    )


@dataclasses.dataclass(frozen=True)
class Mode:
    """Sizes of a run mode."""

    name: str
    cycles: int
    episodes: int  # L exploring episodes per collection
    trials: int
    capacity: int
    n_fqi: int
    n_opt: int
    m_opt: int
    m_opt_tree: int
    n_trees: int
    c2s: tuple[float, ...]
    kernels: tuple[str, ...]
    flat: ch4.Mode
    sweep_cycles: int
    kernels2: tuple[str, ...] = ("tree",)  # the 2-link parts (the thesis uses trees there)
    tree_trials: int | None = None  # the tree kernel's trials and cycles (None: as the Gaussian's):
    tree_cycles: int | None = None  # its refits run on the host CPU (scikit-learn)
    n_jobs: int | None = None  # scikit-learn's n_jobs for the tree refits
    refit_threads: int = 1  # templates refit side by side (host threads)
    tree_group: int = 1  # tree trials run side by side (one host thread each), checkpointed together
    sweep_trials: int = 2  # trials per swept value (Fig. 7.3)

    @property
    def quick(self) -> bool:
        return self.name != "full"


# Full: MT-Gauss at the thesis' settings (5 trials × 20 cycles × 51 episodes: 1.3 s a cycle for all 5
# trials on an H100, results/reproduce/mt-swingup/cycle-timing-nvidia-h100.json). MT-Tree on the
# 1-link task: 2 trials × 10 cycles (side by side in host threads; its 6 templates' forests refit in
# parallel threads), because scikit-learn's per-tree Python overhead holds the GIL: one trial-cycle
# costs 24 refit rounds × 6 forests × 80 trees ≈ 8 s of host time whatever the device (55 s a cycle
# on 2 CPU cores in all), so 5 × 20 × 3 trial-cycles do not fit a device call. The 2-link swing-up
# runs MT-Gauss only (the thesis used trees there).
FULL = Mode(
    "full", 20, 50, 5, 1024, 12, 1000, 100, 500, 80, C2S, ("gauss", "tree"),
    ch4.Mode("mt-full", 8, (5, 5), 150, 5, None, True, ()), 10, ("gauss",), 2, 10,
    sweep_trials=2, refit_threads=6, tree_group=2,
)  # fmt: skip
QUICK = Mode(
    "quick", 5, 20, 2, 256, 8, 200, 20, 100, 20, (0.005, 0.075), ("gauss", "tree"),
    ch4.Mode("mt-quick", 5, (2, 2), 20, 2, None, True, ()), 4, tree_trials=1, sweep_trials=1,
)  # fmt: skip
SMOKE = Mode(
    "smoke", 2, 4, 1, 64, 2, 4, 2, 2, 4, (0.075,), ("gauss",),
    ch4.Mode("mt-smoke", 2, (1, 1), 3, 1, None, True, ()), 2, sweep_trials=1,
)  # fmt: skip


def learner_config(setting: Setting, mode: Mode, kernel: str, n_min: int | None = None) -> mt_fqi.Config:
    return mt_fqi.Config(
        capacity=mode.capacity,
        n_fqi=mode.n_fqi,
        n_opt=mode.n_opt,
        m_opt=mode.m_opt_tree if kernel == "tree" else mode.m_opt,
        kernel=kernel,
        n_trees=mode.n_trees,
        n_min=n_min or setting.n_min,
        n_jobs=mode.n_jobs,
        refit_threads=mode.refit_threads,
    )


# ---------------------------------------------------------------------------------------------
# One method's trials, checkpointed per trial group


def learn(
    setting: Setting,
    kernel: str,
    mode: Mode,
    seed: int,
    tag: str,
    *,
    lam: float = 0.025,
    n_min: int | None = None,
    trials: int | None = None,
    **task_overrides,
) -> dict:
    """All trials of MT-``kernel`` on ``setting``: Gaussian trials vmapped in one group, tree trials
    in groups of ``mode.tree_group`` (one host thread each); each group checkpointed by runloop
    (resumable).

    Returns:
      dict with ``return`` (n, C) greedy returns, ``explore`` (n, C), ``templates`` / ``valid``
      (n, C, K) greedy sequences, ``n_data`` (n, C, P), ``final_actions`` (n, T, A),
      ``final_templates`` (n, T), ``final_obs`` (n, T, O), ``wall_s`` (n,), ``episodes`` (C,).
    """
    task = setting.make_task(**task_overrides)
    lib = setting.library
    cfg = learner_config(setting, mode, kernel, n_min)
    params = setting.params(lam=lam)
    ec = smdp.ExecutorConfig(max_segments=setting.max_segments)
    ec_full = smdp.ExecutorConfig(max_segments=setting.max_segments, record="full")
    tree = kernel == "tree"
    trials = trials or (mode.tree_trials if tree and mode.tree_trials else mode.trials)
    group = min(mode.tree_group, trials) if tree else trials
    if trials % group:
        raise ValueError(f"trials={trials} must be a multiple of the tree group {group} (Mode.tree_group)")
    c = mode.tree_cycles if tree and mode.tree_cycles else mode.cycles
    k, p = setting.max_segments, lib.n_templates
    t, a, o = task.spec.horizon, task.action_dim, task.obs_dim
    state0 = {
        "return": np.zeros((trials, c), np.float32),
        "explore": np.zeros((trials, c), np.float32),
        "templates": np.zeros((trials, c, k), np.int32),
        "valid": np.zeros((trials, c, k), bool),
        "n_data": np.zeros((trials, c, p), np.int32),
        "final_actions": np.zeros((trials, t, a), np.float32),
        "final_templates": np.zeros((trials, t), np.int32),
        "final_obs": np.zeros((trials, t, o), np.float32),
        "wall_s": np.zeros((trials,), np.float64),
        "done": np.zeros((), np.int32),
    }
    base = jax.random.PRNGKey(seed)

    def step(state, _key):
        i = int(state["done"])
        t0 = time.perf_counter()
        keys = jnp.stack([jax.random.fold_in(base, j) for j in range(i, i + group)])
        one = mt_fqi.init_learner(cfg, params, lib, task)
        learners = jax.tree.map(lambda x: jnp.stack([x] * group), one)
        new = {name: np.array(v) for name, v in state.items()}
        for cyc in range(c):
            ck = jax.vmap(lambda kk, cyc=cyc: jax.random.fold_in(kk, cyc))(keys)
            learners, m = mt_fqi.cycle_batch(
                ck, task, lib, cfg, params, learners, mode.episodes, executor_config=ec, seed=seed + 7 * i + cyc
            )
            new["return"][i : i + group, cyc] = np.asarray(m["greedy_return"])
            new["explore"][i : i + group, cyc] = np.asarray(m["explore_return"])
            new["templates"][i : i + group, cyc] = np.asarray(m["greedy_templates"])
            new["valid"][i : i + group, cyc] = np.asarray(m["greedy_valid"])
            new["n_data"][i : i + group, cyc] = np.asarray(m["n_data"])
        for b in range(group):
            model = jax.tree.map(lambda x, b=b: x[b], learners.model)
            ep = mt_fqi.collect(keys[b], task, lib, cfg, params, model, 1, explore=False, executor_config=ec_full)
            new["final_actions"][i + b] = np.asarray(ep.trajectory.actions[0])
            new["final_templates"][i + b] = np.asarray(ep.trajectory.extras["template"][0])
            new["final_obs"][i + b] = np.asarray(ep.trajectory.observations[0])
        new["wall_s"][i : i + group] = (time.perf_counter() - t0) / group
        new["done"] = np.asarray(i + group, np.int32)
        return new, {"trial": i, "best": float(np.max(new["return"][i : i + group], axis=1).mean())}

    run_config = {
        "setting": setting.key,
        "kernel": kernel,
        "mode": mode.name,
        "trials": trials,
        "seed": seed,
        "lam": lam,
        "n_min": n_min or setting.n_min,
        "group": group,
        "overrides": {key: float(v) for key, v in task_overrides.items()},
        "commit": commit(),
    }
    options = runloop.RunOptions(
        run_dir=RUNS / tag / f"MT-{kernel}" / run_id(),
        iterations=trials // group,
        checkpoint_every=1,
        resume=True,
        progress=False,
        cost_key=None,
        steps_key=None,
    )
    result = runloop.run(jax.random.PRNGKey(seed), step, state0, options, config=run_config)
    out = {name: np.asarray(v) for name, v in result.state.items() if name != "done"}
    out["episodes"] = np.arange(1, c + 1) * (mode.episodes + 1)
    out["dt"] = task.spec.dt
    out["names"] = lib.names
    return out


def learn_flat(setting: ch4.Setting, mode: Mode, seed: int, tag: str, **task_overrides) -> dict:
    """Flat LAWER (thesis Ch. 4, τ = 4) on ``setting`` with ``mode.flat``'s budget."""
    return ch4.learn(setting, "LAWER", mode.flat, seed, f"{NAME}-{tag}", task_overrides=task_overrides)


# ---------------------------------------------------------------------------------------------
# Measures


PEAKS = ("m1", "m2", "m3", "m4")


def peak_count(templates: np.ndarray, valid: np.ndarray, names: tuple[str, ...]) -> int:
    """Number of peak templates (m1–m4) in a greedy sequence (2 per swing)."""
    return int(sum(1 for t, v in zip(templates, valid, strict=True) if v and names[int(t)] in PEAKS))


def best(curve: dict) -> float:
    """Trial mean of the best greedy return over the cycles ("maximum average reward", §7.9)."""
    return float(np.mean(np.max(curve["return"], axis=1)))


def mean_curve(curve: dict, cycles: int | None = None) -> float:
    """Trial mean of the greedy return averaged over the (first ``cycles``) cycles (area under the
    learning curve)."""
    return float(np.mean(curve["return"][:, :cycles]))


def return_at(curve: dict, episodes: float) -> float:
    """Trial-mean greedy return at the last evaluation with at most ``episodes`` episodes (the first if none)."""
    idx = max(int(np.searchsorted(curve["episodes"], episodes, side="right")) - 1, 0)
    return float(np.mean(curve["return"][:, idx]))


def final_peaks(curve: dict) -> float:
    t, v = curve["templates"][:, -1], curve["valid"][:, -1]
    return float(np.mean([peak_count(t[i], v[i], curve["names"]) for i in range(t.shape[0])]))


# ---------------------------------------------------------------------------------------------
# Parts


def _swingup(mode: Mode, seed: int, trials: int | None) -> tuple[dict, dict, dict]:
    curves: dict = {}
    for c2 in mode.c2s:
        for kernel in mode.kernels:
            curves[(c2, f"MT-{kernel}")] = learn(SWINGUP, kernel, mode, seed, f"swingup-c2={c2}", trials=trials, c2=c2)
        curves[(c2, "flat")] = learn_flat(ch4.SETTINGS["pendulum"], mode, seed, f"swingup-c2={c2}", c2=c2)
    results = _swingup_results(mode, curves)
    figures = {
        "fig7_2_learning_curves": _fig_curves(curves, mode.c2s),
        "fig7_1_torques": _fig_torques(curves, mode.c2s),
    }
    data = {
        f"c2={c2}/{m}": {"best": best(cv), "mean": mean_curve(cv), "final": float(np.mean(cv["return"][:, -1]))}
        for (c2, m), cv in curves.items()
    }
    return results, figures, data


SWEEP_LAMS = (0.005, 0.0125, 0.025, 0.05, 0.1)
SWEEP_NMINS = (3, 5, 7, 10, 15)


def _sweep(mode: Mode, seed: int, trials: int | None) -> tuple[dict, dict, dict]:
    """Fig. 7.3 (c₂ = 0.025): λ for MT-Gauss and MT-Tree, n_min for MT-Tree (λ = 0.025). Budget:
    ``mode.sweep_cycles`` cycles, ``mode.sweep_trials`` trials (tree: 1) per value; quick: λ only, MT-Gauss."""
    small = dataclasses.replace(mode, cycles=mode.sweep_cycles, trials=trials or mode.sweep_trials,
                                tree_cycles=mode.sweep_cycles, tree_trials=1)  # fmt: skip
    lams = SWEEP_LAMS if not mode.quick else (0.005, 0.025, 0.1)
    kernels = mode.kernels if not mode.quick else ("gauss",)
    sweep: dict = {}
    for lam in lams:
        for kernel in kernels:
            sweep[(f"MT-{kernel}", "lam", lam)] = learn(
                SWINGUP, kernel, small, seed, f"sweep-lam={lam}", lam=lam, c2=0.025
            )
    if "tree" in kernels:
        for n_min in SWEEP_NMINS:
            sweep[("MT-tree", "n_min", n_min)] = learn(
                SWINGUP, "tree", small, seed, f"sweep-nmin={n_min}", n_min=n_min, c2=0.025
            )
    by: dict = {}
    for (m, what, val), cv in sweep.items():
        by.setdefault(f"{m} {what}", {})[val] = best(cv)
    spread = {name: max(abs(v - max(vals.values())) / abs(max(vals.values())) for v in vals.values())
              for name, vals in by.items()}  # fmt: skip
    results = {"sweep_spread": max(spread.values()), "spread": spread}
    data = {name: {str(k): v for k, v in vals.items()} for name, vals in by.items()}
    return results, {"fig7_3_sweep": _fig_sweep(by)}, data


def _fig_sweep(by: dict):
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4))
    for name, vals in by.items():
        ax = axes[1] if name.endswith("n_min") else axes[0]
        keys = sorted(vals)
        ax.plot(keys, [vals[k] for k in keys], marker="o", label=name)
    axes[0].set_xscale("log")
    axes[0].set_xlabel("λ")
    axes[1].set_xlabel("n_min")
    for ax in axes:
        ax.set_ylabel("best greedy return")
        ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def _swingup_results(mode: Mode, curves: dict) -> dict:
    r: dict = {"c2s": mode.c2s, "kernels": mode.kernels}
    hard = 0.075
    if (hard, "MT-gauss") in curves or (hard, "MT-tree") in curves:
        mts = [best(curves[(hard, f"MT-{k}")]) for k in mode.kernels]
        r["mt_best_075"] = max(mts)
        r["flat_best_075"] = best(curves[(hard, "flat")])
        r["best_075"] = {"MT": r["mt_best_075"], "flat": r["flat_best_075"]}
        r["ratio_075"] = r["mt_best_075"] / r["flat_best_075"]
    first = {c2: curves[(c2, f"MT-{mode.kernels[0]}")]["episodes"][0] for c2 in mode.c2s}
    r["early"] = {
        c2: {
            "flat": return_at(curves[(c2, "flat")], first[c2]),
            "MT": float(np.mean([np.mean(curves[(c2, f"MT-{k}")]["return"][:, 0]) for k in mode.kernels])),
        }
        for c2 in mode.c2s
    }
    r["final_vs_flat"] = {c2: {"MT": max(best(curves[(c2, f"MT-{k}")]) for k in mode.kernels),
                               "flat": best(curves[(c2, "flat")])} for c2 in mode.c2s}  # fmt: skip
    if "tree" in mode.kernels and "gauss" in mode.kernels:  # over the cycles both ran (full: tree 10, Gauss 20)
        r["efficiency"] = {}
        for c2 in mode.c2s:
            tree, gauss = curves[(c2, "MT-tree")], curves[(c2, "MT-gauss")]
            n = min(tree["return"].shape[1], gauss["return"].shape[1])
            r["efficiency"][c2] = {"tree": mean_curve(tree, n), "gauss": mean_curve(gauss, n)}
    k0 = "MT-tree" if "tree" in mode.kernels else f"MT-{mode.kernels[0]}"
    r["peaks"] = {str(c2): final_peaks(curves[(c2, k0)]) for c2 in mode.c2s}
    return r


def fewer_swings(peaks: dict) -> bool:
    """Peak counts (by c₂ as str) non-increasing in c₂ and fewer at the largest than the smallest."""
    ordered = [peaks[k] for k in sorted(peaks, key=float)]
    return all(b <= a for a, b in itertools.pairwise(ordered)) and ordered[-1] < ordered[0]


def _gaps(by_c2: dict, first: str, second: str) -> dict:
    """{c₂: value[first] − value[second]} (a claim "first above second" holds where every gap is > 0)."""
    return {str(c2): v[first] - v[second] for c2, v in by_c2.items()}


def _pairs(by_c2: dict, first: str, second: str) -> str:
    return "; ".join(f"c₂ {c2}: {first} {v[first]:.0f}, {second} {v[second]:.0f}" for c2, v in by_c2.items())


def _above_everywhere(claim: str, description: str, paper: str, key: str, first: str, second: str) -> ClaimSpec:
    """The claim "``first`` above ``second`` at every c₂" on ``results[key]`` ({c₂: {name: value}});
    it applies only where the run has that key."""
    return ClaimSpec(
        claim,
        description,
        paper,
        Holds(lambda v: all(x > 0 for x in v.values())),
        ours=lambda r: _gaps(r[key], first, second),
        shown=lambda r: _pairs(r[key], first, second),
        when=_ran(key),
    )


def _ran(*keys: str) -> Callable[[dict], bool]:
    return lambda r: all(k in r for k in keys)


CLAIMS = {
    "mt-swingup": table(
        ClaimSpec(
            "fig7.2b-mt-best",
            "1-link, c₂ = 0.075: best average (greedy) reward of motion-template learning",
            PAPER["swingup-0.075"][0],
            Within(rel=0.15),
            ours="mt_best_075",
            when=_ran("mt_best_075"),
        ),
        ClaimSpec(
            "fig7.2b-flat-best",
            "1-link, c₂ = 0.075: best average reward of flat LAWER",
            PAPER["swingup-0.075"][1],
            Within(rel=0.15),
            ours="flat_best_075",
            when=_ran("flat_best_075"),
        ),
        ClaimSpec(
            "fig7.2b-mt-above-flat",
            "1-link, c₂ = 0.075: MT ends above flat RL (best reward)",
            "MT > flat",
            Ordering(("MT", "flat"), relation=">", fmt=".1f"),
            ours="best_075",
            when=_ran("best_075"),
        ),
        ClaimSpec(
            "fig7.2b-ratio",
            "1-link, c₂ = 0.075: MT / flat best reward (thesis −38.5 / −48.6)",
            round(38.5 / 48.6, 3),
            Within(rel=0.15),
            ours="ratio_075",
            when=_ran("ratio_075"),
        ),
        _above_everywhere(
            "fig7.2-flat-early",
            "flat RL ahead early (its greedy return after ≈ one MT collection of episodes, every c₂)",
            "flat > MT early",
            "early",
            "flat",
            "MT",
        ),
        _above_everywhere(
            "fig7.2-mt-higher",
            "MT reaches a higher best reward than flat RL at every c₂",
            "MT > flat",
            "final_vs_flat",
            "MT",
            "flat",
        ),
        _above_everywhere(
            "fig7.2-tree-efficient",
            "the tree kernel is more sample-efficient than the Gaussian (mean greedy reward over the cycles both ran)",
            "tree > Gauss",
            "efficiency",
            "tree",
            "gauss",
        ),
        ClaimSpec(
            "fig7.1-fewer-swings",
            "fewer swings as c₂ grows (peak templates of the final greedy sequence, trial mean)",
            "non-increasing in c₂",
            Holds(fewer_swings),
            ours="peaks",
        ),
    ),
}


def _swingup2(mode: Mode, seed: int, trials: int | None) -> tuple[dict, dict, dict]:
    setting = _swingup2_setting()
    curves = {f"MT-{k}": learn(setting, k, mode, seed, "swingup2", trials=trials) for k in mode.kernels2}
    curves["flat"] = learn_flat(flat_swingup2(), mode, seed, "swingup2")
    mts = {m: best(cv) for m, cv in curves.items() if m.startswith("MT")}
    results = {
        "mt_best": max(mts.values()),
        "flat_best": best(curves["flat"]),
        "best": {"MT": max(mts.values()), "flat": best(curves["flat"])},
        "flat_stagnates": _stagnation(curves["flat"]),
    }
    results["ratio"] = results["mt_best"] / results["flat_best"]
    data = {
        m: {"best": best(cv), "mean": mean_curve(cv), "final": float(np.mean(cv["return"][:, -1]))}
        for m, cv in curves.items()
    }
    return (
        results,
        {
            "fig7_5a_learning_curves": _fig_curves({(0, m): cv for m, cv in curves.items()}, (0,)),
            "fig7_4_torques": _fig_torques2(curves),
        },
        data,
    )


def _stagnation(curve: dict) -> float:
    """Relative improvement of flat LAWER's best greedy return over the second half of its cycles."""
    r = curve["return"].mean(axis=0)
    half = len(r) // 2
    first, last = np.max(r[: max(half, 1)]), np.max(r)
    return float((last - first) / abs(first))


CLAIMS_SWINGUP2 = table(
    ClaimSpec("fig7.5a-mt-best", "2-link swing-up: best average reward of motion-template learning",
              PAPER["swingup2"][0], Within(rel=0.15), ours="mt_best"),
    ClaimSpec("fig7.5a-flat-best", "2-link swing-up: best average reward of flat LAWER (stagnates)",
              PAPER["swingup2"][1], Within(rel=0.15), ours="flat_best"),
    ClaimSpec("fig7.5a-mt-above-flat", "2-link swing-up: MT above flat RL (best reward)", "MT > flat",
              Ordering(("MT", "flat"), relation=">", fmt=".1f"), ours="best"),
    ClaimSpec("fig7.5a-ratio", "2-link swing-up: MT / flat best reward (thesis −15.6 / −28.7)", round(15.6 / 28.7, 3),
              Within(rel=0.15), ours="ratio"),
    ClaimSpec("fig7.5a-flat-stagnates", "flat RL stagnates (relative gain of its best reward in its second half)",
              "stagnates", Holds(AtMost(0.1, note="≤ 10 % gain")), ours="flat_stagnates"),
)  # fmt: skip


# ---------------------------------------------------------------------------------------------
# 2-link balancing (§7.8.3)


def lqr_gain(task, state_weight=(10.0, 10.0, 1.0, 1.0), torque_weight=(1e-3, 1e-3)) -> np.ndarray:
    """(n, 2n) the LQR gain of the upright linearisation (``tasks.base.lqr_gain``): the "intuitive"
    initial mean of a linear balancer (u = −K x)."""
    return base.lqr_gain(task, state_weight, torque_weight)


def balance_setting() -> Setting:
    """m0 (index 0): −K1 q − K2 q̇ [K1, K2 row-major]; m1 (index 1): K1 (p − q) − K2 q̇ for d s
    [K1, K2, p, d]; extended state [q, q̇, F, u_t] (7): the kernel reads q and q̇ (F and u_t dropped:
    the post-push velocities encode F)."""
    task = registry.make("balance-2link", reward="ch7")
    k = lqr_gain(task)
    gains = np.concatenate([k[:, :2].reshape(-1), k[:, 2:].reshape(-1)])
    g_std = 0.3 * np.abs(gains) + 20.0
    g_low = np.concatenate([np.full(4, -500.0), np.full(4, -200.0)])
    g_high = np.concatenate([np.full(4, 3000.0), np.full(4, 1000.0)])
    chain = task.params.chain
    p_low, p_high = np.asarray(chain.joint_low) * 0.9, np.asarray(chain.joint_high) * 0.9
    m1_mean = np.concatenate([gains, [0.0, 0.3, 0.3]])
    m1_std = np.concatenate([g_std, [0.2, 0.4, 0.15]])
    m1_low = np.concatenate([g_low, p_low, [0.05]])
    m1_high = np.concatenate([g_high, p_high, [1.0]])
    metric = (10.0, 10.0, 100.0, 100.0, 0.0, 0.0, 0.0)
    return Setting(
        key="balance2",
        task="balance-2link",
        library=mt.push_recovery_templates(n_joints=2),
        state_metric=(metric, metric),
        init_mean=(tuple(gains), tuple(m1_mean)),
        init_std=(tuple(g_std), tuple(m1_std)),
        low=(tuple(g_low), tuple(m1_low)),
        high=(tuple(g_high), tuple(m1_high)),
        eta_exp=25.0,
        n_min=8,
        max_segments=2,
        task_overrides=(("reward", "ch7"),),
    )


@dataclasses.dataclass(frozen=True)
class BalanceMode:
    cycles: int
    episodes: int  # per push per collection (thesis: 20)
    trials: int


BALANCE_MODES = {"full": BalanceMode(15, 20, 5), "quick": BalanceMode(4, 6, 1), "smoke": BalanceMode(1, 2, 1)}


def with_force(task, force: float):
    """``task`` (analytic or its MJX twin) with every episode pushed by ``force`` N·s."""
    p = sim.analytic_task(task).params
    f = jnp.full(p.push_low.shape, force, p.push_low.dtype)
    return sim.with_task_params(task, p.replace(push_low=f, push_high=f))


def balance_task(backend: str = "analytic"):
    """``balance-2link`` with the Ch. 7 reward on ``backend`` (``"mjx"``: ``balance-2link-mjx``).

    Raises:
      ValueError: an unknown backend.
    """
    return registry.make(twin_name("balance-2link", backend), reward="ch7")


def learn_balance(
    mode: Mode, seed: int, tag: str, trials: int | None = None, kernel: str = "tree", backend: str = "analytic"
) -> dict:
    """MT learning of push recovery for the pushes :data:`FORCES` (one buffer set for all), trials
    checkpointed one by one, on ``backend``'s physics. Returns ``return`` / ``first`` (first
    template) / ``fell`` (n, C, F) of the greedy episodes per push, ``final_actions`` (n, F, T, 2),
    ``final_templates`` (n, F, T)."""
    setting = balance_setting()
    bm = BALANCE_MODES[mode.name]
    trials = trials or bm.trials
    base_task = balance_task(backend)
    pushed = [with_force(base_task, f) for f in FORCES]
    lib = setting.library
    cfg = learner_config(setting, mode, kernel)
    params = setting.params()
    ec = smdp.ExecutorConfig(max_segments=2)
    ec_full = smdp.ExecutorConfig(max_segments=2, record="full")
    c, nf, t = bm.cycles, len(FORCES), base_task.spec.horizon
    state0 = {
        "return": np.zeros((trials, c, nf), np.float32),
        "first": np.zeros((trials, c, nf), np.int32),
        "fell": np.zeros((trials, c, nf), bool),
        "final_actions": np.zeros((trials, nf, t, 2), np.float32),
        "final_templates": np.zeros((trials, nf, t), np.int32),
        "wall_s": np.zeros((trials,), np.float64),
        "done": np.zeros((), np.int32),
    }
    base = jax.random.PRNGKey(seed)

    def step(state, _key):
        i = int(state["done"])
        t0 = time.perf_counter()
        key = jax.random.fold_in(base, i)
        learner = mt_fqi.init_learner(cfg, params, lib, base_task)
        data, model = learner.data, learner.model
        new = {name: np.array(v) for name, v in state.items()}
        for cyc in range(c):
            ck = jax.random.fold_in(key, cyc)
            for j, task in enumerate(pushed):
                eps = mt_fqi.collect(
                    jax.random.fold_in(ck, j), task, lib, cfg, params, model, bm.episodes, executor_config=ec
                )
                data, _ = mt_fqi._add_jit(data, lib, eps)
            model = mt_fqi.fit(cfg, params, lib, data, seed=seed + 1000 * i + cyc)
            for j, task in enumerate(pushed):
                g = mt_fqi.collect(ck, task, lib, cfg, params, model, 1, explore=False, executor_config=ec)
                new["return"][i, cyc, j] = float(g.trajectory.episode_return[0])
                new["first"][i, cyc, j] = int(g.segments.template[0, 0])
                new["fell"][i, cyc, j] = bool(g.trajectory.terminated[0])
        for j, task in enumerate(pushed):
            g = mt_fqi.collect(key, task, lib, cfg, params, model, 1, explore=False, executor_config=ec_full)
            new["final_actions"][i, j] = np.asarray(g.trajectory.actions[0])
            new["final_templates"][i, j] = np.asarray(g.trajectory.extras["template"][0])
        new["wall_s"][i] = time.perf_counter() - t0
        new["done"] = np.asarray(i + 1, np.int32)
        return new, {"trial": i}

    options = runloop.RunOptions(
        run_dir=RUNS / tag / f"MT-{kernel}" / run_id(),
        iterations=trials,
        checkpoint_every=1,
        resume=True,
        progress=False,
        cost_key=None,
        steps_key=None,
    )
    run_config = {"setting": "balance2", "mode": mode.name, "trials": trials, "seed": seed, "commit": commit()}
    result = runloop.run(jax.random.PRNGKey(seed), step, state0, options, config=run_config)
    out = {name: np.asarray(v) for name, v in result.state.items() if name != "done"}
    out["episodes"] = np.arange(1, c + 1) * bm.episodes * nf
    out["dt"] = base_task.spec.dt
    out["names"] = lib.names
    return out


def _balance(mode: Mode, seed: int, trials: int | None, backend: str = "analytic") -> tuple[dict, dict, dict]:
    tag = "balance2" if backend == "analytic" else f"balance2-{backend}"  # checkpoints never mix
    curve = learn_balance(mode, seed, tag, trials, backend=backend)
    first = curve["first"][:, -1]  # (n, F): template of the first decision after the last cycle
    hip = {f"{f:g}": float(np.mean(first[:, j] == 1)) for j, f in enumerate(FORCES)}
    balanced = {f"{f:g}": float(np.mean(~curve["fell"][:, -1, j])) for j, f in enumerate(FORCES)}
    results = {"ankle_hip_share": hip, "balanced_share": balanced}
    data = {
        "ankle_hip_share": hip,
        "balanced_share": balanced,
        "final_return": {f"{f:g}": float(np.mean(curve["return"][:, -1, j])) for j, f in enumerate(FORCES)},
        "wall_s": curve["wall_s"].tolist(),
    }
    return (
        results,
        {"fig7_6_balance_torques": _fig_balance(curve), "fig7_5b_balance_curve": _fig_balance_curve(curve)},
        data,
    )


CLAIMS["mt-sweep"] = table(
    ClaimSpec(
        "fig7.3-robust",
        "robust over λ and n_min (largest relative gap of a swept value's best reward to the best)",
        "wide range works",
        Holds(AtMost(0.25, note="within 25 % of the best")),
        ours="sweep_spread",
    ),
)
CLAIMS["mt-balance2"] = table(
    ClaimSpec(
        "fig7.6-ankle-small",
        "F = 10 and 15 N·s: the ankle strategy (m0 only) — share of trials whose greedy policy starts with m1",
        "0 (m0 only)",
        Holds(lambda v: max(v["10"], v["15"]) < 0.5),
        ours="ankle_hip_share",
    ),
    ClaimSpec(
        "fig7.6-hip-large",
        "F = 20 and 25 N·s: the ankle-hip strategy (m1 → m0) — share of trials starting with m1",
        "1 (m1 → m0)",
        Holds(lambda v: min(v["20"], v["25"]) >= 0.5),
        ours="ankle_hip_share",
    ),
    ClaimSpec(
        "fig7.5b-balanced",
        "every push is balanced by the learned policy (share of trials without a fall, per push)",
        "all balanced",
        Holds(lambda v: min(v.values()) >= 0.5),
        ours="balanced_share",
    ),
)


# ---------------------------------------------------------------------------------------------
# Figures


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _fig_curves(curves: dict, c2s: Iterable[float]):
    plt = _plt()
    c2s = tuple(c2s)
    fig, axes = plt.subplots(1, len(c2s), figsize=(4.5 * len(c2s), 3.4), squeeze=False)
    for ax, c2 in zip(axes[0], c2s, strict=True):
        for (cc, method), cv in curves.items():
            if cc != c2:
                continue
            mean, sd = cv["return"].mean(axis=0), cv["return"].std(axis=0)
            ax.plot(cv["episodes"], mean, marker=".", label=method)
            ax.fill_between(cv["episodes"], mean - sd, mean + sd, alpha=0.2)
        ax.set_title(f"c₂ = {c2}")
        ax.set_xlabel("episodes")
        ax.set_ylabel("greedy return")
        ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def _fig_torques(curves: dict, c2s: Iterable[float]):
    plt = _plt()
    c2s = tuple(c2s)
    fig, axes = plt.subplots(2, len(c2s), figsize=(4.5 * len(c2s), 5.0), squeeze=False)
    colors = plt.get_cmap("tab10")
    for j, c2 in enumerate(c2s):
        mts = [m for (cc, m) in curves if cc == c2 and m.startswith("MT")]
        cv = curves[(c2, mts[-1])]
        ax = axes[0][j]
        u, tpl, dt = cv["final_actions"][0, :, 0], cv["final_templates"][0], cv["dt"]
        time_s = np.arange(u.shape[0]) * dt
        for p, name in enumerate(cv["names"]):
            sel = tpl == p
            if sel.any():
                ax.plot(time_s[sel], u[sel], ".", color=colors(p), label=name, markersize=4)
        ax.plot(time_s, u, "-", color="0.7", lw=0.6, zorder=0)
        ax.set_title(f"{mts[-1]}, c₂ = {c2}")
        ax.set_ylabel("torque (N·m)")
        ax.legend(fontsize=7, ncol=3)
        flat = curves[(c2, "flat")]
        ax = axes[1][j]
        uf = flat["actions"][0, -1, :, 0]
        ax.plot(np.arange(uf.shape[0]) * dt, uf, "-", color="k", lw=0.8)
        ax.set_title(f"flat LAWER, c₂ = {c2}")
        ax.set_xlabel("time (s)")
        ax.set_ylabel("torque (N·m)")
    fig.tight_layout()
    return fig


def _fig_balance(curve: dict):
    plt = _plt()
    fig, axes = plt.subplots(2, len(FORCES), figsize=(3.6 * len(FORCES), 4.6), squeeze=False, sharex=True)
    colors = plt.get_cmap("tab10")
    dt = curve["dt"]
    for j, f in enumerate(FORCES):
        u, tpl = curve["final_actions"][0, j], curve["final_templates"][0, j]
        time_s = np.arange(u.shape[0]) * dt
        for row, joint in enumerate(("ankle", "hip")):
            ax = axes[row][j]
            for p, name in enumerate(curve["names"]):
                sel = tpl == p
                if sel.any():
                    ax.plot(time_s[sel], u[sel, row], ".", color=colors(p), markersize=2, label=name)
            ax.set_title(f"F = {f:g} N·s, {joint}")
            ax.set_ylabel("torque (N·m)")
            if row == 1:
                ax.set_xlabel("time (s)")
        axes[0][j].legend(fontsize=7)
    fig.tight_layout()
    return fig


def _fig_balance_curve(curve: dict):
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5, 3.4))
    for j, f in enumerate(FORCES):
        r = curve["return"][:, :, j]
        ax.plot(curve["episodes"], r.mean(axis=0), marker=".", label=f"F = {f:g} N·s")
    ax.set_xlabel("episodes")
    ax.set_ylabel("greedy return")
    ax.set_yscale("symlog")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def _fig_torques2(curves: dict):
    plt = _plt()
    mts = [m for m in curves if m.startswith("MT")]
    cv = curves[mts[-1]]
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.4))
    colors = plt.get_cmap("tab10")
    u, tpl, dt = cv["final_actions"][0], cv["final_templates"][0], cv["dt"]
    time_s = np.arange(u.shape[0]) * dt
    for j, joint in enumerate(("shoulder", "elbow")):
        ax = axes[j]
        for p, name in enumerate(cv["names"]):
            sel = tpl == p
            if sel.any():
                ax.plot(time_s[sel], u[sel, j], ".", color=colors(p), markersize=4, label=name)
        ax.plot(time_s, u[:, j], "-", color="0.7", lw=0.6, zorder=0)
        ax.set_title(f"{mts[-1]}: {joint} torque")
        ax.set_xlabel("time (s)")
        ax.legend(fontsize=7, ncol=3)
    ax = axes[2]  # stick figure: bold postures at the template switches
    q = cv["final_obs"][0, :, :2]
    switch = np.flatnonzero(np.diff(tpl, prepend=-2) != 0)
    for t in range(0, q.shape[0], 3):
        _stick(ax, q[t], "0.8", 0.6)
    for t in switch:
        if tpl[t] >= 0:
            _stick(ax, q[t], colors(int(tpl[t])), 2.0)
    ax.set_aspect("equal")
    ax.set_title("postures (bold: template switches)")
    fig.tight_layout()
    return fig


def _stick(ax, q, color, lw):
    """The 2-link arm at angles q (from upright, relative elbow), links of 1 m."""
    p1 = np.array([-np.sin(q[0]), np.cos(q[0])])
    p2 = p1 + np.array([-np.sin(q[0] + q[1]), np.cos(q[0] + q[1])])
    ax.plot([0, p1[0], p2[0]], [0, p1[1], p2[1]], "-", color=color, lw=lw)


# ---------------------------------------------------------------------------------------------
# Runner


RUNNERS: dict[str, Callable] = {
    "mt-swingup": _swingup,
    "mt-sweep": _sweep,
    "mt-swingup2": _swingup2,
    "mt-balance2": _balance,
}
CLAIMS["mt-swingup2"] = CLAIMS_SWINGUP2


def run_parts(
    args: ExperimentArgs, parts: Iterable[str] = PARTS, mode: Mode | None = None, experiment: str = NAME
) -> Report:
    """Run the selected parts (⊆ :data:`PARTS`) and collect their claims.

    Raises:
      ValueError: an unknown part.
    """
    parts = check_parts(parts, RUNNERS, args.backend, MJX_PARTS)
    experiment = on_backend(experiment, args.backend)
    mode = mode or (QUICK if args.quick else FULL)
    claims, figures, data = [], {}, {"mode": mode.name, "parts": list(parts), "backend": args.backend}
    for p in parts:
        t0 = time.perf_counter()
        if args.backend == "analytic":
            results, f, d = RUNNERS[p](mode, args.seed, args.trials)
        else:
            results, f, d = RUNNERS[p](mode, args.seed, args.trials, backend=args.backend)
        claims += evaluate(CLAIMS[p], results)
        figures |= f
        data[p] = {**d, "part_wall_s": time.perf_counter() - t0}
    summary = f"Mode `{mode.name}`, backend `{args.backend}`, parts {', '.join(parts)}: "
    summary += "; ".join(_budget(p, mode) for p in parts)
    summary += (
        ". Timings are indicative (the device is in the header). The claims are sensitive to the segment limit and "
        "the shortest template duration, the terminal rule at artificial episode ends, the reward's scale and the "
        "reading of 'maximum average reward' (module docstring of tasks/experiments/mt_rl.py)."
    )
    return Report(
        experiment=experiment, quick=mode.quick, claims=claims, summary_md=summary, figures=figures, data=data
    )


def _budget(part: str, mode: Mode) -> str:
    if part == "mt-balance2":
        b = BALANCE_MODES[mode.name]
        return (
            f"balancing {b.trials} trial(s), {b.cycles} cycles of {b.episodes} episodes per push × {len(FORCES)} "
            f"pushes, MT-tree ({mode.n_trees} trees, M_opt = {mode.m_opt_tree})"
        )
    if part == "mt-sweep":
        return (
            f"mt-sweep: λ ∈ {SWEEP_LAMS if not mode.quick else (0.005, 0.025, 0.1)}"
            f"{'' if mode.quick else f', n_min ∈ {SWEEP_NMINS} (MT-tree, 1 trial)'}, {mode.sweep_trials} trial(s) of "
            f"{mode.sweep_cycles} cycles per value, c₂ = 0.025"
        )
    kernels = mode.kernels if part == "mt-swingup" else mode.kernels2
    learner = (
        f"buffers {mode.capacity} per template, L = {mode.n_fqi}, N_opt = {mode.n_opt}, M_opt = {mode.m_opt} "
        f"(tree {mode.m_opt_tree}), {mode.n_trees} trees"
    )
    flat = f"{mode.flat.n_cycles} cycles × {sum(mode.flat.episodes)} episodes, L = {mode.flat.n_iterations}"
    return (
        f"{part}: {mode.trials} trials of {mode.cycles} cycles × ({mode.episodes} + 1) episodes, "
        f"MT-{'/'.join(kernels)} ({learner}); flat LAWER {flat}"
    )


def run(args: ExperimentArgs) -> Report:
    return run_parts(args, tuple(RUNNERS) if args.backend == "analytic" else MJX_PARTS)


def _part_runner(part: str):
    def run_part(args: ExperimentArgs) -> Report:
        return run_parts(args, (part,), experiment=part)

    return run_part


register(
    Experiment(
        name=NAME,
        description="motion-template RL: SMDP-FQI with optimized LAWER vs flat LAWER (thesis Ch. 7)",
        run=run,
        source="thesis Ch. 7 §7.8–7.9 (Figs. 7.1–7.6)",
        backends=BACKENDS,  # on mjx: MJX_PARTS only
    )
)
for _part in RUNNERS:
    register(
        Experiment(
            name=_part,
            description=f"motion-template RL, part {_part!r} only (thesis Ch. 7)",
            run=_part_runner(_part),
            source="thesis Ch. 7 §7.8",
            backends=BACKENDS if _part in MJX_PARTS else ("analytic",),
        )
    )
