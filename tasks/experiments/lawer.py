"""Reproduction ``lawer``: thesis Ch. 4 — LAWER vs CE-Tree / CE-LWR / CE-Net (Figs. 4.1–4.3, run times).

Sub-experiments (each also registered on its own, ``mpjax reproduce lawer-<part>``):

* ``pendulum`` — Fig. 4.1: pendulum swing-up at c₂ = 0.005 and 0.025, LAWER vs the three
  CE-FQI baselines; learned torque profiles from the bottom (swing count, smoothness mean |Δu|).
* ``tau`` — Fig. 4.2(a): LAWER on the pendulum (c₂ = 0.005) over τ ∈ {1, 2, 4, 8, 16}.
* ``acrobot`` — Fig. 4.2(b): LAWER vs CE-Tree on the acrobot swing-up.
* ``puddle`` — Fig. 4.3: LAWER vs CE-Tree on the dynamic puddle worlds, 2-D and 3-D; 3-D
  force profiles.
* ``runtime`` — the run-time table (thesis §4.6): one full pendulum learning run (c₂ = 0.005)
  of LAWER and of CE-Tree in this process, wall time (compilation included) and ratio; LAWER
  then runs once more, its wall time without compilation (``compiled_s``).

Claims (thesis §4.5–4.6; spec part 1 §3.11 and §4 items 2–8): the tables :data:`CLAIMS`, one
per part, judged against the part's results; every ordering claim compares trial means of the
greedy (exploration-free) evaluation return, the accumulated undiscounted reward of one
episode from the fixed start after each cycle.

Settings (thesis §4.5): γ = 0.99; pendulum L = 150, D = diag(30, 3), D_A = diag(2), 5 + 5
episodes × 150 steps per cycle, 10 trials; acrobot L = 100, D = diag(20, 23.6, 10, 10.5),
D_A = diag(2), 25 + 25 × 100; puddle L = 50, 2-D D = diag(10, 10, 2.5, 2.5), D_A =
diag(2.5, 2.5), 3-D D = diag(8, 8, 8, 2, 2, 2), D_A = diag(1, 1, 1), 20 + 20 × 50; α₀ = 3;
CE 10 / 25 / 64 samples, 30 % elite, 3 iterations; CE-Tree 20 trees, K = all inputs, n_min = 2;
CE-Net 2 × 10, Rprop, 600 epochs; exploration noise N(0, 1) for the CE methods.

**Chosen** (the texts are silent; spec part 1 §5):

* Cycles per run: pendulum 6 (9000 transitions at the end), acrobot 8, puddle worlds 8.
  The thesis' x-axes were lost; the CE-Tree run time (below) makes longer runs unaffordable
  on the shared 2-core CPU of this session (its cost grows with the square of the cycles).
* LAWER's kernels are truncated to the K = 256 nearest samples of each query
  (``lawer.Config(kernel="neighbours")``, the largest weight left out is reported by
  ``lawer.Result.truncated_weight``: ≈ 5e-3 on a 12 000-sample pendulum data set): the dense
  kernels (3 N² floats) cost ≈ 2 s per FQI iteration at N = 12 000 on this CPU, 150
  iterations per cycle. An approximation the thesis does not make (its kernels are exact).
* Trials: pendulum 10 (thesis), acrobot and puddle worlds 5.
* τ = 4 (the thesis' Ch. 7 value; our sweep, the ``tau`` part, shows the range); LAWER ridge
  λ = 1e-3 (an early version of :mod:`mpjax.value.lawer` gave NaN Q solves with its default
  1e-6 on the repeated bottom start state in float32; all runs here use 1e-3); CE-LWR the same
  D, D_A and λ; σ_init = half the action range.
* The first cycle's data come from uniformly random actions; random starts are the tasks'
  ``start="random"`` distributions (tasks/*.py); same for all methods.
* The same number L of FQI iterations for the CE methods as for LAWER on each task.
* Swing count (Fig. 4.1 c/d): the number of reversals of θ̇ (hysteresis 0.5 rad/s) before the
  pendulum first comes within 0.3 rad of the top; −1 if it never does. Smoothness: mean |Δu|
  per step of the greedy torque profile of the last cycle (N·m), trial mean.
* "Comparable" (LAWER ≈ CE-Tree): final returns within 10 % of each other; "slightly better":
  LAWER's final mean ≥ CE-LWR's and CE-Net's; "works for a large range of τ": every swept τ
  within 25 % of the best τ's final return; "CE-Tree faster early": its mean return over the
  first third of the cycles is higher than LAWER's; "CE-Tree fails in 3-D": its final 3-D return
  is worse than LAWER's by more than 10 % of |LAWER's|.

Acrobot (the full run, 5 trials, 2026-12-25): LAWER's greedy policy swings the first link up
(|θ₁| up to 3.1 rad) but never comes within 0.5 rad of upright with both links and ends at
−805 ± 28, near the −987 of no torque; CE-Tree (5 trials) stays up 16–20 of 100 steps, −272 ± 16.
Four readings the thesis leaves open do not change it (``scripts/lawer_variants.py``, one
trial each, final return): θ₁ observed from the goal, off the angle wrap, −1023; D read as
(θ₁, θ̇₁, θ₂, θ̇₂), −701; K = 1024 neighbours instead of 256, −808; Sutton & Barto's I = 1 kg·m²
at l = 0.5 m, −659 (it no longer swings up: |θ₁| ≤ 2.0 rad). None stays within 0.5 rad of
upright for more than one step; nor does LAWER's greediness τ = 16 instead of 4 (−678, two
steps up), or τ = 2 (−725) and τ = 1 (−919), which steady it in the puddle worlds (none up).
Not yet tried: dense (exact) kernels, other c₁/c₂.

3-D puddle world (the full run, 5 trials each, 2026-12-25): CE-Tree ends at −14 ± 2, LAWER at
−248 ± 39 after a best −61 at cycle 3: its late greedy episodes push against the arena's walls
(31–44 of 50 steps in the last cycle, each paying the boundary penalty 5; 1–29 at cycle 3;
CE-Tree 0–1; ``steps_at_wall``). The cause is LAWER's greediness τ = 4 (ours, from Ch. 7):
``scripts/lawer_variants.py --setting puddle-3d`` (results/compare/lawer-puddle-3d-variants.json)
keeps LAWER off the walls with τ = 2 (5 trials: final −21.7, at most 1 wall step; −39 … −15 from
cycle 3 on) and τ = 1 (3 trials: −21.1, none), not with τ = 16 (−330, 44 steps), V's lower bound
(−253, 37), exact kernels (−142, 22) or K = 1024 (−60, 4, after −280 … −314 in cycles 3–7; one
trial each). At τ ≤ 2 LAWER still ends below CE-Tree (−22 vs −14), so Fig. 4.3(b)'s "CE-Tree
fails in 3-D" misses on our reconstructed world either way. The study keeps τ = 4 (chosen before
these runs; the pendulum's τ sweep has τ = 2 best, τ = 4 within 30 %). In 2-D (no claim misses)
τ = 2 also steadies LAWER: trial-mean greedy return per cycle −25, −24, −17, −15, −62, −68, −17,
−24 (5 trials; two single-trial dips to −266 and −208) against τ = 4's −115 … −264 … −75
(results/compare/lawer-puddle-2d-variants.json).

Finding (measured in this session, pendulum c₂ = 0.005, 6 cycles of 5 + 5 episodes, τ = 4,
one trial each, greedy return per cycle): with an absolute ridge λI and the thesis' upper bound
alone, L = 150 learned a swing-up within 1–4 cycles and then collapsed (−480, −433, −1280,
−193, −1261, −1408 with seed 0; −354, −1444, −1427, −1178, −1428, −1474 with seed 1; L = 20
did not: −545 … −235). Cause: a downward divergence of V — a V error at one sample gives it
Ā ≈ 6 (u ≈ e²⁴), it alone then weights the V fits around it, their local linear models
extrapolate to the successor states below every target, and the error grows each iteration
(mean V −4·10¹⁸ after 150 iterations; the upper bound only stops upward errors). Fixed in
:mod:`mpjax.value.lawer` (**Chosen** there): a ridge relative to the fit's summed weights on
the slopes only (the default; an optional lower bound V ≥ min of the nearby targets,
``lawer.Config(lower_bound=True)``, also stops it). L = 150, relative ridge: c₂ = 0.005 seed 0
−414, −485, −271, −248, −210, −206 (swings 2, 2, 2, 2, 1, 1), seed 1 −637, −258, −258, −248,
−260, −299; c₂ = 0.025 seed 0 −590, −412, −372, −342, −308, −413 (swings 3, 3, 2, 2, 2, 2).
With the lower bound as well: c₂ = 0.005 seed 0 … −378, seed 1 … −404; c₂ = 0.025 … −247.

Budgets (measured in this session on a shared 2-core CPU: indicative). One full pendulum trial
(6 cycles, L = 150): LAWER 42 s incl. compilation (273 s while 4 jobs shared the 2 cores), CE-
Tree 320 s (964 s shared) — its CE max costs 3 × 10 ensemble predictions per sample and FQI
iteration, and its cost grows with the square of the cycles. These walls follow the host's load,
not the code: the ``runtime`` part's LAWER run took 43.7 s (19.9 s compiled) at 7c19a6b and
74.6 s (32.1 s) at 67827b1, with a CE-Tree learner on the other core; the same learner at both
commits, each on one core with the other busy (2026-12-25, 3 runs each, median): first run 95.5 s
at 7c19a6b, 88.0 s at 0cde456, compiled 37.6 s and 35.1 s, equal returns. A full ``lawer`` run (4 methods × 2
c₂ × 10 trials on the pendulum, CE-LWR the slowest; 5 τ × 10 trials; acrobot and puddle worlds 2
methods × 5 trials) is days of CPU time: run its parts (``mpjax reproduce lawer-<part>``), on
more cores. Every method's trials checkpoint through :mod:`mpjax.host.runloop` (one iteration =
one trial, or one vmapped group), so an interrupted run resumes at the next unfinished trial.
``scripts/lawer_learners.py`` learns chosen pendulum learners (``CE-LWR@0.005 ...``) in one
process each, one per core, into folders that the reproduction then reads as done; ``mpjax
reproduce lawer[-PART] --partial`` reports the finished learners and trials meanwhile (read
from snapshots of the checkpoints, nothing learned), marked partial with what is still missing.
``--backend mjx`` (``mpjax reproduce lawer[-PART] --backend mjx``): the same learners on the
tasks' MuJoCo MJX twins (``pendulum-swingup-mjx``, ``acrobot-swingup-mjx``: the analytic
equations and RK4 scheme on MJX, tasks/mjx_tasks.py), every part but the puddle worlds (no
twin); report ``lawer[/PART]-mjx``, runs under ``MODE-mjx/``. The smoke test's LAWER run agrees
with the analytic one's first-cycle greedy return to 1e-4 (float32 rounding; later cycles drift
apart, as learning amplifies rounding); on the 2-core CPU the MJX smoke run takes ≈ 6× the
analytic one's wall time (LAWER 163 s vs 25 s, mostly compilation).

``--quick``: 3 cycles of 2 + 2 episodes, L = 20, 2 trials (vmapped in one call for the JAX
methods), CE-Tree 1 trial, no CE-LWR / CE-Net (full run only), τ ∈ {1, 4, 16} (τ = 4 shares the
pendulum part's run); compilation dominates (≈ 10 distinct programs). The tests use ``SMOKE``
(pendulum, one c₂, LAWER and CE-Tree, 2 cycles).
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Callable, Iterable
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from mpjax.host import runloop
from mpjax.host.bench import commit
from mpjax.host.claims import REST, AtLeast, AtMost, ClaimSpec, Holds, Ordering, Within, evaluate, table
from mpjax.host.report import Report
from mpjax.value import ce_fqi, lawer, online
from tasks import registry
from tasks.experiments import Experiment, ExperimentArgs, RunsPath, check_parts, on_backend, register, twin_name
from tasks.experiments._ch8 import run_id
from tasks.puddle import BOUNDARY_PENALTY

NAME = "lawer"
PARTS = ("pendulum", "tau", "acrobot", "puddle", "runtime")
METHODS = ("LAWER", "CE-Tree", "CE-LWR", "CE-Net")
RUNS = RunsPath(NAME)  # under runs_root(): runs/reproduce, or the --out of `mpjax reproduce`
TAUS = (1.0, 2.0, 4.0, 8.0, 16.0)
TAU = 4.0
RIDGE = 1e-3
NEIGHBOURS = 256  # K of LAWER's truncated kernels (lawer.Config(kernel="neighbours"))
LAWER_OPTIONS = {"kernel": "neighbours", "lower_bound": False}  # the study's; learn(kernel=, lower_bound=)
C2S = (0.005, 0.025)
# thesis §4.6, seconds on a 3.2 GHz P4 Xeon: (LAWER, CE-Tree)
PAPER_RUNTIME = {
    "pendulum": (2780.0, 59900.0),
    "acrobot": (17600.0, 201900.0),
    "puddle-2d": (13700.0, 134400.0),
    "puddle-3d": (24200.0, 212000.0),
}


@dataclasses.dataclass(frozen=True)
class Setting:
    """One Ch. 4 task as the thesis sets it up (§4.5)."""

    key: str
    task: str
    n_iterations: int
    state_metric: tuple
    action_metric: tuple
    n_cycles: int
    trials: int
    cycle_episodes: tuple[int, int]  # episodes per cycle from the fixed start, from random starts
    horizon: int  # steps per collected episode


# Episodes per cycle (thesis §4.5): pendulum 5 + 5 × 150 steps, acrobot 25 + 25 × 100, puddle
# worlds 20 + 20 × 50.
SETTINGS = {
    "pendulum": Setting("pendulum", "pendulum-swingup", 150, (30.0, 3.0), (2.0,), 6, 10, (5, 5), 150),
    "acrobot": Setting("acrobot", "acrobot-swingup", 100, (20.0, 23.6, 10.0, 10.5), (2.0,), 8, 5, (25, 25), 100),
    "puddle-2d": Setting("puddle-2d", "puddle-2d", 50, (10.0, 10.0, 2.5, 2.5), (2.5, 2.5), 8, 5, (20, 20), 50),
    "puddle-3d": Setting(
        "puddle-3d", "puddle-3d", 50, (8.0, 8.0, 8.0, 2.0, 2.0, 2.0), (1.0, 1.0, 1.0), 8, 5, (20, 20), 50
    ),
}


@dataclasses.dataclass(frozen=True)
class Mode:
    """Sizes of a run mode (full, quick or the test's smoke)."""

    name: str
    n_cycles: int | None  # None: the setting's
    episodes: tuple[int, int] | None  # (fixed, random) per cycle; None: the thesis'
    n_iterations: int | None  # None: the setting's L
    trials: int | None  # None: the setting's
    tree_trials: int | None
    vmap: bool
    ce_tasks: tuple[str, ...]  # settings on which CE-LWR / CE-Net run
    c2s: tuple[float, ...] = C2S  # pendulum torque penalties
    backend: str = "analytic"  # "mjx": the tasks' MuJoCo MJX twins (``*-mjx``)
    methods: tuple[str, ...] = METHODS  # the pendulum part's methods (CE-LWR / CE-Net also need ce_tasks)

    @property
    def quick(self) -> bool:
        return self.name != "full"

    @property
    def runs(self) -> str:
        """The mode's run folder: its name, ``-mjx`` added on the MJX twins."""
        return self.name if self.backend == "analytic" else f"{self.name}-{self.backend}"


FULL = Mode("full", None, None, None, None, None, False, ("pendulum",))
QUICK = Mode("quick", 3, (2, 2), 20, 2, 1, True, ())  # CE-LWR / CE-Net only in the full run
SMOKE = Mode("smoke", 2, (1, 1), 3, 1, 1, True, (), (0.005,))  # the test: LAWER and CE-Tree, one c2


MJX_PARTS = ("pendulum", "tau", "acrobot", "runtime")  # the parts whose tasks have an MJX twin


def task_name(setting: Setting, backend: str = "analytic") -> str:
    """The registry name of ``setting``'s task on ``backend`` (``"mjx"``: its ``*-mjx`` twin)."""
    return twin_name(setting.task, backend)


def task_pair(setting: Setting, backend: str = "analytic", **overrides):
    """``(fixed, rand)``: the setting's task from its fixed start and from random starts
    (thesis §4.5: data are collected from both), on ``backend``."""
    start = "default" if setting.task.startswith("puddle") else "bottom"
    name = task_name(setting, backend)
    fixed = registry.make(name, start=start, **overrides)
    rand = registry.make(name, start="random", **overrides)
    return fixed, rand


def online_config(setting: Setting, mode: Mode) -> online.Config:
    """The online cycle loop's config of ``setting`` under ``mode`` (cycles, episodes per cycle)."""
    n_fixed, n_random = setting.cycle_episodes if mode.episodes is None else mode.episodes
    return online.Config(
        n_cycles=mode.n_cycles or setting.n_cycles, n_fixed=n_fixed, n_random=n_random, horizon=setting.horizon
    )


def build(
    setting: Setting,
    method: str,
    mode: Mode,
    task,
    tau: float = TAU,
    per_cycle: int = 1500,
    neighbours: int = NEIGHBOURS,
    kernel: str = "neighbours",
    lower_bound: bool = False,
):
    """(method, params) for ``method`` on ``setting`` (thesis §4.5 constants, module choices;
    LAWER's ``neighbours`` K, its ``kernel`` storage — ``"dense"``: the thesis' exact kernels —
    and its ``lower_bound``, :class:`mpjax.value.lawer.Config`)."""
    n_it = mode.n_iterations or setting.n_iterations
    ds, da = task.obs_dim, task.action_dim
    if method == "LAWER":
        k = min(neighbours, per_cycle)  # the first (smallest) data set must hold K samples
        config = lawer.Config(n_iterations=n_it, kernel=kernel, n_neighbours=k, lower_bound=lower_bound)
        params = lawer.default_params(
            config, setting.state_metric, setting.action_metric, task.action_low, task.action_high, tau=tau, ridge=RIDGE
        )
        return online.lawer_method(config), params
    regressor = {"CE-Tree": "tree", "CE-LWR": "lwr", "CE-Net": "net"}.get(method)
    if regressor is None:
        raise ValueError(f"method={method!r} is not known; allowed: {', '.join(METHODS)}")
    config = ce_fqi.make_config(regressor, ds, da, n_it)
    params = ce_fqi.default_params(
        config,
        task.action_low,
        task.action_high,
        state_metric=setting.state_metric,
        action_metric=setting.action_metric,
        ridge=RIDGE,
    )
    return online.ce_method(config), params


def learn(setting: Setting, method: str, mode: Mode, seed: int, tag: str, trials: int | None = None, **kw) -> dict:
    """All trials of one method on one setting, checkpointed per trial (group) by runloop; resumable.

    Returns:
      dict with ``return`` (n, C), ``actions`` (n, C, T, da), ``observations`` (n, C, T, ds),
      ``wall_s`` (n,) per trial, ``trials`` (n), ``episodes`` (C,) and ``dt``.
    """
    out = _learner(setting, method, mode, seed, tag, trials, partial=False, **kw)
    assert out is not None  # only a partial read finds nothing
    return out


def read_learned(
    setting: Setting, method: str, mode: Mode, seed: int, tag: str, trials: int | None = None, **kw
) -> dict | None:
    """What :func:`learn` returns, read from a snapshot of the run's latest checkpoint, learning
    nothing (a copy, so a learner may be writing it meanwhile): its finished trials (``return``
    etc. have n ≤ ``trials`` rows), or None when it has finished none."""
    return _learner(setting, method, mode, seed, tag, trials, partial=True, **kw)


def _learner(
    setting: Setting, method: str, mode: Mode, seed: int, tag: str, trials: int | None, partial: bool, **kw
) -> dict | None:
    task_overrides = kw.pop("task_overrides", {})
    tau = kw.pop("tau", TAU)
    neighbours = kw.pop("neighbours", NEIGHBOURS)
    lawer_options = {k: kw.pop(k, default) for k, default in LAWER_OPTIONS.items()}
    if kw:
        raise ValueError(
            f"learn: unknown keyword(s) {', '.join(kw)}; allowed: task_overrides, tau, neighbours, kernel, lower_bound"
        )
    fixed, rand = task_pair(setting, mode.backend, **task_overrides)
    cfg = online_config(setting, mode)
    m, params = build(
        setting, method, mode, fixed, tau=tau, per_cycle=cfg.per_cycle, neighbours=neighbours, **lawer_options
    )
    if trials is None:
        trials = (mode.tree_trials if method == "CE-Tree" else mode.trials) or setting.trials
    vmap = mode.vmap and not m.host
    group = trials if vmap else 1
    c, t, da, ds = cfg.n_cycles, cfg.horizon, fixed.action_dim, fixed.obs_dim
    state0 = {
        "return": np.zeros((trials, c), np.float32),
        "actions": np.zeros((trials, c, t, da), np.float32),
        "observations": np.zeros((trials, c, t, ds), np.float32),
        "wall_s": np.zeros((trials,), np.float64),
        "done": np.zeros((), np.int32),
    }
    base = jax.random.PRNGKey(seed)

    def step(state, _key):
        i = int(state["done"])
        keys = jnp.stack([jax.random.fold_in(base, j) for j in range(i, i + group)])
        out = online.run_trials(keys, fixed, rand, m, params, cfg, vmap=vmap)
        new = {k: np.array(v) for k, v in state.items()}
        for k in ("return", "actions", "observations", "wall_s"):
            new[k][i : i + group] = np.asarray(out[k], new[k].dtype)
        new["done"] = np.asarray(i + group, np.int32)
        return new, {
            "trial": i,
            "final_return": float(np.mean(out["return"][:, -1])),
            "wall_s": float(out["wall_s"].sum()),
        }

    run_config = {
        "setting": setting.key,
        "method": method,
        "mode": mode.name,
        "trials": trials,
        "seed": seed,
        "tau": tau,
        "overrides": {k: v if isinstance(v, str) else float(v) for k, v in task_overrides.items()},
        "commit": commit(),
        "cycles": c,
        "episodes": [cfg.n_fixed, cfg.n_random],
        "L": mode.n_iterations or setting.n_iterations,
    }
    if mode.backend != "analytic":  # (analytic runs keep the config their checkpoints were written with)
        run_config["backend"] = mode.backend
    if neighbours != NEIGHBOURS:  # (likewise: only a run with another K records it)
        run_config["neighbours"] = neighbours
    if lawer_options != LAWER_OPTIONS:  # (likewise)
        run_config |= lawer_options
    options = runloop.RunOptions(
        run_dir=RUNS / tag / method / run_id(),
        iterations=trials // group,
        checkpoint_every=1,
        resume=True,
        progress=False,
        cost_key=None,
        steps_key=None,
    )
    if partial:
        state = _read_snapshot(options, step, state0, seed, run_config)
        if state is None:
            return None
    else:
        state = runloop.run(jax.random.PRNGKey(seed), step, state0, options, config=run_config).state
    done = int(state["done"])
    out = {k: np.asarray(v)[:done] for k, v in state.items() if k != "done"}
    out["trials"] = trials
    out["episodes"] = np.arange(1, c + 1) * (cfg.n_fixed + cfg.n_random)
    out["dt"] = fixed.spec.dt
    return out


def _read_snapshot(options: runloop.RunOptions, step, state0: dict, seed: int, run_config: dict) -> dict | None:
    """The latest checkpoint's state of ``options.run_dir`` read from a copy
    (:func:`mpjax.host.runloop.read_snapshot`); None: no finished trial."""
    read = runloop.read_snapshot(jax.random.PRNGKey(seed), step, state0, options, config=run_config)
    if read is None:
        return None
    state = read[0].state
    return state if int(state["done"]) > 0 else None


# ---------------------------------------------------------------------------------------------
# measures


UP_RADIUS = 0.5  # rad: the acrobot counts as up within this distance of upright (angles only)


def steps_up(obs: np.ndarray, radius: float = UP_RADIUS) -> int:
    """Steps of an acrobot episode (obs (T, 4) = [wrap θ₁, wrap θ₂, θ̇₁, θ̇₂], θ₁ from the bottom)
    within ``radius`` of upright: (|θ₁| − π)² + θ₂² < radius²."""
    d2 = (np.abs(obs[:, 0]) - np.pi) ** 2 + obs[:, 1] ** 2
    return int(np.sum(d2 < radius**2))


def steps_at_wall(obs: np.ndarray) -> int:
    """Steps of a puddle-world episode (obs (T, 2k) = [p (k), v (k)]) with the mass against the
    arena's wall (a position coordinate at 0 or 1: pushed out, kept in, its velocity zeroed and
    the boundary penalty paid)."""
    k = obs.shape[-1] // 2
    pos = obs[:, :k]
    return int(np.sum(np.any((pos <= 0.0) | (pos >= 1.0), axis=-1)))


def swing_count(obs: np.ndarray, top: float = 0.3, hysteresis: float = 0.5) -> int:
    """Reversals of θ̇ before |θ| first falls below ``top`` (obs (T, 2) = [wrap θ, θ̇]); −1 if never."""
    theta, omega = obs[:, 0], obs[:, 1]
    reached = np.nonzero(np.abs(theta) < top)[0]
    if reached.size == 0:
        return -1
    sign, count = 0, 0
    for w in omega[: reached[0]]:
        s = 1 if w > hysteresis else (-1 if w < -hysteresis else 0)
        if s and sign and s != sign:
            count += 1
        sign = s or sign
    return count


def smoothness(actions: np.ndarray) -> float:
    """mean |Δu| per step and dimension of action profiles (..., T, da)."""
    return float(np.mean(np.abs(np.diff(actions, axis=-2))))


def _final(curve: dict) -> float:
    return float(np.mean(curve["return"][:, -1]))


def _early(curve: dict) -> float:
    n = max(1, curve["return"].shape[1] // 3)
    return float(np.mean(curve["return"][:, :n]))


def _early_reason(part: Callable[[dict], dict]) -> Callable[[dict], str]:
    """Why a "CE-Tree ahead early" claim misses: both methods' greedy returns per cycle (trial
    means, from ``part(results)``'s ``cycles``) and the cycles that "early" averages."""

    def reason(r: dict) -> str:
        p = part(r)
        if "cycles" not in p:
            return ""
        curves = {m: np.asarray(p["cycles"][m]) for m in ("CE-Tree", "LAWER")}
        n = max(1, len(curves["LAWER"]) // 3)
        trials = {m: len(p["finals"][m]) for m in curves}
        return (
            "; ".join(
                f"{m}'s greedy return per cycle {', '.join(f'{v:.0f}' for v in c)} ({trials[m]} trial(s))"
                for m, c in curves.items()
            )
            + f"; early = the mean over the first {n} of {len(curves['LAWER'])} cycles"
        )

    return reason


# ---------------------------------------------------------------------------------------------
# claims: one table per part, read from the part's results (see each part's function)


def _relative_difference(a: float, b: float) -> float:
    """|a − b| / |b| (b floored at 1e-9): "comparable" returns."""
    return abs(a - b) / max(abs(b), 1e-9)


def _ran(c2: float, *methods: str) -> Callable[[dict], bool]:
    """``when`` of a pendulum claim: the c₂ and every one of ``methods`` ran in this mode."""
    return lambda r: c2 in r and all(m in r[c2]["final"] for m in methods)


def _mean_ci(values) -> str:
    """'mean ± half-width of the 95 % interval (n trials)' of per-trial values."""
    v = np.asarray(values, np.float64)
    half = 1.96 * v.std(ddof=1) / np.sqrt(v.size) if v.size > 1 else float("nan")
    return f"{v.mean():.0f} ± {half:.0f} ({v.size} trial{'s' * (v.size > 1)})"


def _finals(finals: dict, methods: Iterable[str] = ("LAWER", "CE-Tree")) -> str:
    """'final returns M1 mean ± half-width (n trials), … (95 % intervals)' of those of ``methods``
    in ``finals`` ({method: per-trial final returns})."""
    shown = [f"{m} {_mean_ci(finals[m])}" for m in methods if m in finals]
    return f"final returns {', '.join(shown)} (95 % intervals)"


def _comparable_reason(c2: float) -> Callable[[dict], str]:
    """Why LAWER ≈ CE-Tree misses: both methods' final returns with their 95 % intervals."""
    return lambda r: _finals(r[c2]["finals"])


def _ordering_reason(c2: float) -> Callable[[dict], str]:
    """Why LAWER ≥ CE-LWR, CE-Net misses: every method's final returns with their 95 % intervals."""
    return lambda r: _finals(r[c2]["finals"], ("LAWER", "CE-LWR", "CE-Net"))


def _acrobot_end_reason(r: dict) -> str:
    """Why LAWER does not end above CE-Tree on the acrobot: the final returns and how long each
    method's last greedy episode stays near the top."""
    up = r["steps_up"]
    return (
        f"{_finals(r['finals'])}; LAWER's greedy policy swings the first link up in every trial (max |θ₁| "
        f"{min(r['top']['LAWER']):.2f}–{max(r['top']['LAWER']):.2f} rad) but with the second folded: steps "
        f"within {UP_RADIUS} rad of upright (both angles) in the last episode LAWER {up['LAWER']}, CE-Tree "
        f"{up['CE-Tree']} (of {SETTINGS['acrobot'].horizon})" + _acrobot_variants()
    )


def variants_path(setting: str) -> Path:
    """Where ``scripts/lawer_variants.py --setting SETTING`` keeps its rows (the miss reasons read them)."""
    return Path(__file__).resolve().parents[2] / "results" / "compare" / f"lawer-{setting}-variants.json"


ACROBOT_VARIANTS, PUDDLE_3D_VARIANTS = variants_path("acrobot"), variants_path("puddle-3d")


def _read_variants(path: Path) -> dict:
    """The rows of a ``scripts/lawer_variants.py`` JSON, {} when there is none."""
    try:
        return json.loads(path.read_text())["variants"]
    except (OSError, ValueError, KeyError):
        return {}


def _variants_tried(variants: dict, finding: str, row: Callable[[dict], str]) -> str:
    """The readings of ``scripts/lawer_variants.py`` tried so far (:func:`_read_variants`), as a
    clause of a miss reason: ``finding`` (what they show, and what ``row`` formats of each
    variant), then the rows; "" when none was run."""
    if not variants:
        return ""

    def trials(r: dict) -> str:
        n = len(r["final"])
        return f" ({n} trials)" if n > 1 else ""

    tried = "; ".join(f"{v} {row(r)}{trials(r)}" for v, r in variants.items())
    each = "one trial each" if all(len(r["final"]) == 1 for r in variants.values()) else "one trial unless noted"
    return f"; {len(variants)} readings the thesis leaves open {finding}: {tried} ({each}; scripts/lawer_variants.py)"


def _acrobot_variants(path: Path = ACROBOT_VARIANTS) -> str:
    """The acrobot's readings tried (final return, steps up of each), or ""."""
    return _variants_tried(
        _read_variants(path),
        "do not make LAWER stay up (final return, steps up)",
        lambda v: f"{np.mean(v['final']):.0f}, {int(np.max(v['steps_up']))}",
    )


def _puddle_reason(r: dict) -> str:
    """Why LAWER does not beat CE-Tree in the 3-D puddle world: both greedy-return curves, and
    how long LAWER's greedy episodes push against the arena's walls (when ``at_wall`` is known)."""
    lw, tr = np.asarray(r["cycles"]["LAWER"]), np.asarray(r["cycles"]["CE-Tree"])
    best = int(np.argmax(lw))
    text = (
        f"{_finals(r['finals'])}; LAWER's trial-mean greedy return per cycle "
        f"{', '.join(f'{v:.0f}' for v in lw)} — best {lw[best]:.0f} after cycle {best + 1}, then worse: it does "
        f"not hold what it learned; CE-Tree {', '.join(f'{v:.0f}' for v in tr)}"
    )
    if "at_wall" not in r:
        return text + "; cause not found"
    walls = {m: np.asarray(w) for m, w in r["at_wall"].items()}  # (n, C) steps of SETTINGS' horizon
    variants = _read_variants(PUDDLE_3D_VARIANTS)
    horizon = SETTINGS["puddle-3d"].horizon

    def span(w: np.ndarray) -> str:
        return f"{w.min()}–{w.max()}" if w.min() != w.max() else f"{w.min()}"

    return text + (
        f"; where it goes wrong: LAWER's greedy episodes push against the arena's wall (the boundary penalty, "
        f"{BOUNDARY_PENALTY:.0f} a step) in {span(walls['LAWER'][:, -1])} of {horizon} steps in the last cycle, "
        f"{span(walls['LAWER'][:, best])} after cycle {best + 1}; CE-Tree's {span(walls['CE-Tree'][:, -1])}"
        + _variants_tried(
            variants,
            "(best cycle, final return, steps against a wall in the last cycle)",
            lambda v: f"{np.max(np.mean(v['returns'], axis=0)):.0f}, {np.mean(v['final']):.0f}, {max(v['at_wall'])}",
        )
        + _puddle_held(variants, float(np.mean(r["finals"]["CE-Tree"])))
    )


def _puddle_held(variants: dict, tree_final: float) -> str:
    """Which readings keep LAWER off the walls in the 3-D puddle world (at most one step against
    a wall in every trial's last greedy episode), and whether they end above CE-Tree's final."""
    held = {v: float(np.mean(r["final"])) for v, r in variants.items() if max(r["at_wall"]) <= 1}
    if not held:
        return ""
    side = "above" if min(held.values()) > tree_final else ("below" if max(held.values()) < tree_final else "about")
    return (
        f"; LAWER holds its policy off the walls only under {', '.join(held)} (final "
        f"{', '.join(f'{f:.0f}' for f in held.values())}), ending {side} CE-Tree's {tree_final:.0f}"
    )


def _swings_reason(c2: float, method: str) -> Callable[[dict], str]:
    """Why a swing-count claim misses: the per-trial counts (−1: never reached the top)."""
    return lambda r: f"per-trial swing counts {sorted(r[c2]['swing_counts'][method])}"


def _pendulum_claims(c2: float) -> tuple[ClaimSpec, ...]:
    want = 1 if c2 == C2S[0] else 2  # swings up with one swing at the low torque penalty, two at the high
    return (
        ClaimSpec(
            f"fig4.1-c2={c2}-lawer~tree",
            f"c2={c2}: LAWER's final return comparable to CE-Tree's (relative difference)",
            "comparable",
            AtMost(0.10, fmt=".2f"),
            ours=lambda r: _relative_difference(r[c2]["final"]["LAWER"], r[c2]["final"]["CE-Tree"]),
            when=_ran(c2, "LAWER", "CE-Tree"),
            miss_reason=_comparable_reason(c2),
        ),
        ClaimSpec(
            f"fig4.1-c2={c2}-lawer>=ce-lwr,net",
            f"c2={c2}: LAWER slightly better than CE-LWR and CE-Net (final returns)",
            "LAWER ≥ CE-LWR, CE-Net",
            Ordering(("LAWER", REST), ">=", fmt=".1f"),
            ours=lambda r: {m: v for m, v in r[c2]["final"].items() if m in ("LAWER", "CE-LWR", "CE-Net")},
            when=lambda r: _ran(c2, "LAWER")(r) and not {"CE-LWR", "CE-Net"}.isdisjoint(r[c2]["final"]),
            miss_reason=_ordering_reason(c2),
        ),
        *(
            ClaimSpec(
                f"fig4.1-c2={c2}-{m}-swings",
                f"c2={c2}: {m}'s greedy policy swings up with {want} swing(s) (median over trials; −1: none)",
                float(want),
                Within(),
                ours=(c2, "swings", m),
                when=_ran(c2, m),
                miss_reason=_swings_reason(c2, m),
            )
            for m in METHODS
        ),
        ClaimSpec(
            f"fig4.1-c2={c2}-smooth",
            f"c2={c2}: LAWER's torques smoother than the CE methods' (mean |Δu| per step, N·m)",
            "LAWER smooth, CE jerky",
            Ordering(("LAWER", REST), "<", fmt=".3f"),
            ours=(c2, "smooth"),
            when=lambda r: _ran(c2, "LAWER")(r) and len(r[c2]["smooth"]) > 1,
        ),
    )


CLAIMS = {
    # results: {c2: {"final" | "swings" | "smooth": {method: value}}} for the c₂ values and methods run
    "pendulum": table(_pendulum_claims(c2) for c2 in C2S),
    # results: {"taus": the swept τ, "shortfall": the largest final-return shortfall vs the best τ}
    "tau": table(
        ClaimSpec(
            "fig4.2a-tau-range",
            lambda r: (
                f"LAWER works for a large range of τ ({', '.join(map(str, r['taus']))}): largest final-return "
                "shortfall vs the best τ"
            ),
            "works for a large range",
            AtMost(0.25, fmt=".2f"),
            ours="shortfall",
            miss_reason=lambda r: (
                "final returns (trial means) "
                + ", ".join(f"τ = {t:g}: {r['final'][t]:.0f}" for t in r["taus"])
                + f"; within 25 % of the best: τ ∈ {{{', '.join(f'{t:g}' for t in r['working'])}}} "
                "(the thesis' τ values are not given)"
            ),
        )
    ),
    # results: {"early" | "final": {method: mean return}}, in the order each claim prints them
    "acrobot": table(
        ClaimSpec(
            "fig4.2b-acrobot-tree-early",
            "acrobot: CE-Tree learns faster early (mean return over the first third of the cycles)",
            "CE-Tree > LAWER early",
            Ordering(("CE-Tree", "LAWER"), fmt=".1f"),
            ours="early",
            miss_reason=_early_reason(lambda r: r),
        ),
        ClaimSpec(
            "fig4.2b-acrobot-lawer-end",
            "acrobot: LAWER ends with the better policy (final return)",
            "LAWER > CE-Tree at the end",
            Ordering(("LAWER", "CE-Tree"), fmt=".1f"),
            ours="final",
            miss_reason=_acrobot_end_reason,
        ),
    ),
    # results: {world: {"early" | "final" | "smooth": {method: value}}}
    "puddle": table(
        (
            ClaimSpec(
                f"fig4.3-{k}-tree-early",
                f"{k}: CE-Tree has an advantage early (mean return over the first third of the cycles)",
                "CE-Tree > LAWER early",
                Ordering(("CE-Tree", "LAWER"), fmt=".1f"),
                ours=(k, "early"),
                miss_reason=_early_reason(lambda r, k=k: r[k]),
            )
            for k in ("puddle-2d", "puddle-3d")
        ),
        ClaimSpec(
            "fig4.3b-3d-tree-fails",
            "puddle-3d: CE-Tree has problems finding a good policy, LAWER performs well (final returns; "
            "CE-Tree worse by > 10 % of |LAWER|)",
            "LAWER ≫ CE-Tree",
            Holds(lambda v: v["LAWER"] - v["CE-Tree"] > 0.1 * abs(v["LAWER"]), fmt=".1f"),
            ours=("puddle-3d", "final"),
            miss_reason=lambda r: _puddle_reason(r["puddle-3d"]),
        ),
        ClaimSpec(
            "fig4.3cd-3d-smooth",
            "puddle-3d: LAWER's forces smooth, CE-Tree's jerky (mean |Δa| per step, N)",
            "LAWER smooth, CE-Tree near-random",
            Ordering(("LAWER", "CE-Tree"), "<", fmt=".3f"),
            ours=("puddle-3d", "smooth"),
        ),
    ),
    # results: {"runtime_s": {method: mean wall time of a trial}, "ratio": CE-Tree / LAWER}
    "runtime": table(
        ClaimSpec(
            "runtime-pendulum-ratio",
            "pendulum full run: CE-Tree / LAWER wall time, same process (thesis 59900 s / 2780 s ≈ 21.5)",
            PAPER_RUNTIME["pendulum"][1] / PAPER_RUNTIME["pendulum"][0],
            AtLeast(10.0, note="an order of magnitude"),
            ours="ratio",
            miss_reason=lambda r: (
                f"compilation: LAWER's first run {r['runtime_s']['LAWER']:.1f} s includes "
                f"{r['runtime_s']['LAWER'] - r['compiled_s']['LAWER']:.0f} s of compiling; CE-Tree "
                f"{r['runtime_s']['CE-Tree']:.0f} s over LAWER's next run in the same process "
                f"({r['compiled_s']['LAWER']:.1f} s) is {r['runtime_s']['CE-Tree'] / r['compiled_s']['LAWER']:.1f}"
            ),
        ),
        ClaimSpec(
            "runtime-pendulum-lawer-100x",
            "pendulum full LAWER run (incl. compilation) ≥ 100× faster than the thesis' 2780 s",
            PAPER_RUNTIME["pendulum"][0] / 100.0,
            AtMost(PAPER_RUNTIME["pendulum"][0] / 100.0, unit="s"),
            ours=("runtime_s", "LAWER"),
            miss_reason=lambda r: (
                f"compilation: the first run {r['runtime_s']['LAWER']:.1f} s, the next one in the same process "
                f"{r['compiled_s']['LAWER']:.1f} s ({PAPER_RUNTIME['pendulum'][0] / r['compiled_s']['LAWER']:.0f}× "
                "the thesis)"
            ),
        ),
    ),
}


# ---------------------------------------------------------------------------------------------
# parts: each runs its learners and returns (results for its claims, figures, data)


def pendulum_tag(mode: Mode, c2: float) -> str:
    """The run folder (under the reproduction's runs) of the pendulum part's learners at ``c2``."""
    return f"{mode.runs}/pendulum-c2-{c2}"


def setting_tag(mode: Mode, key: str) -> str:
    """The run folder of the acrobot's and the puddle worlds' learners (``key`` of :data:`SETTINGS`)."""
    return f"{mode.runs}/{key}"


class _Learned:
    """The learners of one part: each :func:`learn` call, and in a partial read which are missing."""

    def __init__(self, mode: Mode, seed: int, trials: int | None, partial: bool) -> None:
        self.mode, self.seed, self.trials, self.partial = mode, seed, trials, partial
        self.pending: list[str] = []  # "METHOD@LABEL (k/n trials)" of the unfinished ones

    def __call__(self, setting: Setting, method: str, tag: str, label: str, **kw) -> dict | None:
        return self.run(setting, method, self.mode, tag, self.trials, label, **kw)

    def run(self, setting: Setting, method: str, mode: Mode, tag: str, trials, label: str, **kw) -> dict | None:
        fn = read_learned if self.partial else learn
        c = fn(setting, method, mode, self.seed, tag, trials, **kw)
        if c is None:
            self.pending.append(f"{method}@{label} (not started)")
        elif len(c["return"]) < c["trials"]:
            self.pending.append(f"{method}@{label} ({len(c['return'])}/{c['trials']} trials)")
        return c


def _pendulum(learned: _Learned) -> tuple[dict, dict, dict] | None:
    mode, setting = learned.mode, SETTINGS["pendulum"]
    curves = {}
    for c2 in mode.c2s:
        for method in METHODS:
            if method not in mode.methods or (method in ("CE-LWR", "CE-Net") and "pendulum" not in mode.ce_tasks):
                continue
            c = learned(setting, method, pendulum_tag(mode, c2), f"c2={c2}", task_overrides={"c2": c2})
            if c is not None:  # None: a partial read of a learner not started
                curves[(c2, method)] = c
    if not curves:
        return None
    results = {}
    for c2 in mode.c2s:
        ran = {m: curves[(c2, m)] for m in METHODS if (c2, m) in curves}
        if not ran:
            continue
        results[c2] = {
            "final": {m: _final(c) for m, c in ran.items()},
            "swings": {m: float(np.median([swing_count(o[-1]) for o in c["observations"]])) for m, c in ran.items()},
            "smooth": {m: smoothness(c["actions"][:, -1]) for m, c in ran.items()},
            "trials": {m: len(c["return"]) for m, c in ran.items()},
            "finals": {m: c["return"][:, -1].tolist() for m, c in ran.items()},
            "swing_counts": {m: [swing_count(o[-1]) for o in c["observations"]] for m, c in ran.items()},
        }
    figures = {"fig4_1": _fig_4_1(curves, METHODS)}
    data = {f"{m}@c2={c2}": _summary(c) for (c2, m), c in curves.items()}
    return results, figures, data


def _all_learned(curves: dict) -> bool:
    """Every learner of a part read something (a partial read judges a part only when all did)."""
    return all(c is not None for c in curves.values())


def _tau(learned: _Learned) -> tuple[dict, dict, dict] | None:
    mode, setting = learned.mode, SETTINGS["pendulum"]
    taus = TAUS if not mode.quick else (1.0, 4.0, 16.0)
    c2 = C2S[0]

    def tag(tau):  # τ = TAU is the pendulum part's LAWER run at c₂ = 0.005: share its checkpoint
        return pendulum_tag(mode, c2) if tau == TAU and c2 in mode.c2s else f"{mode.runs}/tau-{tau}"

    curves = {
        tau: learned(setting, "LAWER", tag(tau), f"tau={tau}", tau=tau, task_overrides={"c2": c2}) for tau in taus
    }
    if not _all_learned(curves):
        return None
    fin = {tau: _final(c) for tau, c in curves.items()}
    best = max(fin.values())
    short = {tau: (best - v) / max(abs(best), 1e-9) for tau, v in fin.items()}
    results = {
        "taus": taus,
        "shortfall": max(short.values()),
        "final": fin,
        "working": [tau for tau in taus if short[tau] <= 0.25],
    }
    figures = {"fig4_2a": _fig_curves({f"τ={t}": c for t, c in curves.items()}, "pendulum, c2=0.005: τ sweep")}
    return results, figures, {f"tau={t}": _summary(c) for t, c in curves.items()}


def _acrobot(learned: _Learned) -> tuple[dict, dict, dict] | None:
    setting = SETTINGS["acrobot"]
    curves = {m: learned(setting, m, setting_tag(learned.mode, "acrobot"), "acrobot") for m in ("LAWER", "CE-Tree")}
    if not _all_learned(curves):
        return None
    lw, tr = curves["LAWER"], curves["CE-Tree"]
    results = {
        "early": {"CE-Tree": _early(tr), "LAWER": _early(lw)},
        "final": {"LAWER": _final(lw), "CE-Tree": _final(tr)},
        "finals": {m: c["return"][:, -1].tolist() for m, c in curves.items()},
        "cycles": {m: c["return"].mean(axis=0).tolist() for m, c in curves.items()},
        # the last greedy episode per trial: the highest |θ₁| reached and the steps spent near upright
        "top": {m: np.abs(c["observations"][:, -1, :, 0]).max(axis=-1).tolist() for m, c in curves.items()},
        "steps_up": {m: [steps_up(o[-1]) for o in c["observations"]] for m, c in curves.items()},
    }
    figures = {"fig4_2b": _fig_curves(curves, "acrobot swing-up")}
    return results, figures, {m: _summary(c) for m, c in curves.items()}


def _puddle(learned: _Learned) -> tuple[dict, dict, dict] | None:
    curves = {}
    for k in ("puddle-2d", "puddle-3d"):
        for m in ("LAWER", "CE-Tree"):
            curves[(k, m)] = learned(SETTINGS[k], m, setting_tag(learned.mode, k), k)
    if not _all_learned(curves):
        return None
    results = {}
    for k in ("puddle-2d", "puddle-3d"):
        lw, tr = curves[(k, "LAWER")], curves[(k, "CE-Tree")]
        results[k] = {
            "early": {"CE-Tree": _early(tr), "LAWER": _early(lw)},
            "final": {"LAWER": _final(lw), "CE-Tree": _final(tr)},
            "smooth": {"LAWER": smoothness(lw["actions"][:, -1]), "CE-Tree": smoothness(tr["actions"][:, -1])},
            "cycles": {m: c["return"].mean(axis=0).tolist() for m, c in (("LAWER", lw), ("CE-Tree", tr))},
            "finals": {m: c["return"][:, -1].tolist() for m, c in (("LAWER", lw), ("CE-Tree", tr))},
            # steps against a wall in each trial's greedy episode of each cycle (n, C)
            "at_wall": {
                m: [[steps_at_wall(o) for o in trial] for trial in np.asarray(c["observations"])]
                for m, c in (("LAWER", lw), ("CE-Tree", tr))
            },
        }
    figures = {
        "fig4_3ab": _fig_puddle(curves),
        "fig4_3cd": _fig_forces({m: curves[("puddle-3d", m)] for m in ("LAWER", "CE-Tree")}),
    }
    return results, figures, {f"{m}@{k}": _summary(c) for (k, m), c in curves.items()}


def _runtime(learned: _Learned) -> tuple[dict, dict, dict] | None:
    setting = SETTINGS["pendulum"]
    mode = dataclasses.replace(learned.mode, vmap=False)
    walls, again = {}, {}
    for m in ("LAWER", "CE-Tree"):
        # LAWER runs one more trial in the same process: its wall time without compilation
        n = (learned.trials or 1) + (m == "LAWER")
        c = learned.run(setting, m, mode, f"{mode.runs}/runtime", n, "runtime")
        if c is None or len(c["wall_s"]) < n:  # the wall times of a whole run, or none
            return None
        walls[m] = float(c["wall_s"][0])  # the first run, compilation included
        again[m] = float(np.mean(c["wall_s"][1:])) if n > 1 else walls[m]
    results = {"runtime_s": walls, "ratio": walls["CE-Tree"] / walls["LAWER"], "compiled_s": again}
    data = {"runtime_s": walls, "compiled_s": again, "thesis_s": PAPER_RUNTIME, "mode": mode.name}
    return results, {}, data


RUNNERS = {"pendulum": _pendulum, "tau": _tau, "acrobot": _acrobot, "puddle": _puddle, "runtime": _runtime}


def _summary(curve: dict) -> dict:
    return {
        "return_mean": curve["return"].mean(axis=0).tolist(),
        "return_final": curve["return"][:, -1].tolist(),
        "episodes": curve["episodes"].tolist(),
        "wall_s": curve["wall_s"].tolist(),
        "smoothness": smoothness(curve["actions"][:, -1]),
    }


# ---------------------------------------------------------------------------------------------
# figures


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _curve(ax, c, label):
    mean = c["return"].mean(axis=0)
    n = c["return"].shape[0]
    half = 1.96 * c["return"].std(axis=0, ddof=1) / np.sqrt(n) if n > 1 else np.zeros_like(mean)
    ax.plot(c["episodes"], mean, marker="o", ms=3, label=label)
    ax.fill_between(c["episodes"], mean - half, mean + half, alpha=0.2)  # 95 % CI (thesis' error bars)


def _fig_curves(curves: dict, title: str):
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5, 3.5))
    for name, c in curves.items():
        _curve(ax, c, str(name))
    ax.set(xlabel="episodes", ylabel="evaluation return", title=title)
    ax.legend(fontsize=8)
    return fig


def _fig_4_1(curves: dict, methods) -> object:
    plt = _plt()
    fig, axes = plt.subplots(2, 2, figsize=(10, 7))
    for j, c2 in enumerate(C2S):
        if not any((c2, m) in curves for m in methods):
            continue
        for m in methods:
            if (c2, m) in curves:
                _curve(axes[0, j], curves[(c2, m)], f"{m} ({len(curves[(c2, m)]['return'])} trials)")
                c = curves[(c2, m)]
                t = np.arange(c["actions"].shape[2]) * c["dt"]
                axes[1, j].plot(t, c["actions"][0, -1, :, 0], label=m)
        axes[0, j].set(xlabel="episodes", ylabel="evaluation return", title=f"({'ab'[j]}) pendulum, c2={c2}")
        axes[1, j].set(xlabel="t (s)", ylabel="u (N·m)", title=f"({'cd'[j]}) learned torques, c2={c2} (trial 1)")
        axes[0, j].legend(fontsize=8)
        axes[1, j].legend(fontsize=8)
    fig.tight_layout()
    return fig


def _fig_puddle(curves: dict):
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.5))
    for j, k in enumerate(("puddle-2d", "puddle-3d")):
        for m in ("LAWER", "CE-Tree"):
            _curve(axes[j], curves[(k, m)], m)
        axes[j].set(xlabel="episodes", ylabel="evaluation return", title=f"({'ab'[j]}) {k}")
        axes[j].legend(fontsize=8)
    fig.tight_layout()
    return fig


def _fig_forces(curves: dict):
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.5), sharey=True)
    for j, (m, c) in enumerate(curves.items()):
        t = np.arange(c["actions"].shape[2]) * c["dt"]
        for d in range(c["actions"].shape[3]):
            axes[j].plot(t, c["actions"][0, -1, :, d], label=f"a{d + 1}")
        axes[j].set(xlabel="t (s)", ylabel="force (N)", title=f"({'cd'[j]}) puddle-3d, {m} (trial 1)")
        axes[j].legend(fontsize=8)
    fig.tight_layout()
    return fig


# ---------------------------------------------------------------------------------------------
# entry points


def run_parts(
    args: ExperimentArgs, parts: Iterable[str] = PARTS, mode: Mode | None = None, experiment: str = NAME
) -> Report:
    """Run the selected sub-experiments (``parts`` ⊆ :data:`PARTS`) and collect their claims.

    Raises:
      ValueError: an unknown part, or one without an MJX twin on ``--backend mjx``.
    """
    parts = check_parts(parts, PARTS, args.backend, MJX_PARTS)
    mode = dataclasses.replace(mode or (QUICK if args.quick else FULL), backend=args.backend)
    experiment = on_backend(experiment, mode.backend)
    claims, figures, data = [], {}, {"mode": mode.name, "parts": list(parts), "backend": mode.backend}
    t0 = time.perf_counter()
    learned = _Learned(mode, args.seed, args.trials, args.partial)
    judged = []
    for p in parts:
        out = RUNNERS[p](learned)
        if out is None:  # a partial read: the part's learners have not all started
            continue
        results, f, d = out
        claims += evaluate(CLAIMS[p], results)
        figures |= f
        data[p] = d
        judged.append(p)
    data["wall_s"] = time.perf_counter() - t0
    data["pending"] = learned.pending
    n_pass = sum(c.passed for c in claims)
    summary = (
        f"Mode `{mode.name}`; backend `{mode.backend}`; parts {', '.join(judged) or 'none yet'}; "
        f"{n_pass}/{len(claims)} claims pass. "
        "Timings are from a shared 2-core CPU (indicative). The thesis' learning-curve values were "
        "lost in extraction, so every claim is an ordering or a property, not a number."
    )
    if args.partial:
        summary += (
            " **Partial report** (``--partial``): read from the learners' checkpoints, nothing learned; a "
            "claim whose learners have not started is left out, and an unfinished learner's claims use "
            "its finished trials (``trials`` in the results)."
        )
    return Report(
        experiment=experiment,
        quick=mode.quick,
        claims=claims,
        summary_md=summary,
        figures=figures,
        data=data,
        partial="; ".join(learned.pending),
    )


def run(args: ExperimentArgs) -> Report:
    return run_parts(args, PARTS if args.backend == "analytic" else MJX_PARTS)


def _part_runner(part: str):
    def run_part(args: ExperimentArgs) -> Report:
        return run_parts(args, (part,), experiment=f"{NAME}/{part}")

    return run_part


register(
    Experiment(
        name=NAME,
        description="LAWER vs CE-Tree / CE-LWR / CE-Net (pendulum, τ sweep, acrobot, puddle worlds, run times)",
        run=run,
        source="thesis Ch. 4 §4.5–4.6 (Figs. 4.1–4.3, run-time paragraph)",
        partial=True,
        backends=("analytic", "mjx"),  # on mjx without the puddle worlds (no MJX twin)
    )
)
for _part in PARTS:
    register(
        Experiment(
            name=f"{NAME}-{_part}",
            description=f"LAWER reproduction, sub-experiment {_part!r} only",
            run=_part_runner(_part),
            source="thesis Ch. 4 §4.5–4.6",
            partial=True,
            backends=("analytic", "mjx") if _part in MJX_PARTS else ("analytic",),
        )
    )
