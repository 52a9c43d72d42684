"""Soaks (issue 26, item 4): long runs of the library's compiled calls, checked for NaN, recompilation
and memory growth; writes ``results/reliability/soak.json`` and ``results/reliability/soak.png``.

    python scripts/soak.py                          # the issue's sizes, one soak after another
    python scripts/soak.py --soaks cmaes,rollout    # some of them (the report keeps the others')
    python scripts/soak.py --scale 0.01             # a smoke run: 1/100 of the iterations
    python scripts/soak.py --scale 10               # a long run

The soaks (iterations at ``--scale 1``; each is a loop of calls of one compiled program, timed,
counted and sampled per call):

* ``cmaes``: 10⁵ CMA-ES generations (:mod:`mpjax.search.cmaes`, n = 70, λ = 16, float32, σ₀ = 0.5)
  on a shifted rotated ellipsoid f(x) = Σ_i 10^{6 i/(n−1)} z_i², z = Q (x − x*) (Q a random
  rotation, x* ~ U[−1, 1]^n, both seeded), started at 0: one run that keeps going after it has
  converged (no restart), in calls of 1000 generations, each a jitted ``lax.scan`` of
  :func:`mpjax.search.base.generation` (the step :func:`mpjax.search.base.run` scans) carrying
  the :class:`~mpjax.search.base.SearchCarry` from call to call. Per call it records σ (last,
  min, max), the best cost, the condition of C and the flat-fitness and rejected counts.
* ``aico``: 10⁴ AICO solves (:func:`mpjax.planning.aico.solve`, Algorithm 2, linearised rollout,
  η = 1, tolerance 10⁻⁴, ≤ 100 iterations, float64: the setting under which
  :mod:`benchmarks.aico` converges) of that benchmark's 4-link balancing problem
  (:class:`benchmarks.aico.Problem`: task ``balance-4link``, via-point and upright goal, torque
  and joint limits) at T = 100 steps (1 s: the benchmark's quick horizon; at T = 500 one solve
  costs ~0.2 s on a 2-core CPU, 10⁴ of them half an hour), each problem perturbed: the push's
  velocity jump in x₀ scaled by U[0.8, 1.2] per joint, the via-point angles q_via + U[−0.05,
  0.05]⁴. 100 problems per call, through :func:`mpjax.planning.aico.map_problems`.
* ``cgb``: 10⁴ CGB decisions (:mod:`mpjax.grasping.cgb`, d = 1, capacity 200, σ_s² = 0.1² as in
  the ``cgb-bandit`` reproduction) on ``bandit-1d`` reward functions: each round draws a new
  function, starts from 4 equispaced points, and makes decisions — one jitted ask → noisy pull →
  tell call each, the action brought to the host as a robot's loop would — until the GP buffer
  holds its capacity (N = 4 … 200); then the next round. 100 decisions per sample.
* ``rollout``: 10⁶ episodes of ``balance-4link`` (T = 500) under uniform-random torques
  (:func:`mpjax.policies.uniform_random`), ``record="summary"``, in calls of 20 000 episodes of one
  :func:`mpjax.rollout.compile_rollout` program (with its early exit), summarised by
  :func:`mpjax.rollout.summarize`.

``--scale`` multiplies the iterations; the iterations per call are the default ones, or fewer so
that a soak has at least 4 calls, and the total is rounded up to whole calls.

Criteria, per soak (each recorded with pass/fail):

* **NaN**: the outputs of every call (state, metrics, plans, trajectories: every float) hold no
  NaN; an infinity counts as a defect too unless the library flags it as its own marker (a
  rollout episode that turned non-finite has return −inf and is counted in ``nonfinite_count``;
  ``inf`` must equal that count, and is 0 here).
* **Recompilation**: XLA compilations are counted with JAX's logging (``jax_log_compiles``: the
  "Compiling ..." records, which include the small programs of eager operations) and,
  cross-checked, with ``jax.monitoring``'s backend-compile events; after the first call there
  must be none.
* **Memory**: the resident set size (``/proc/self/statm``) after every call; after the warm-up
  (the first 20 % of the calls, at least the first) a least-squares line RSS(iteration) gives the
  slope (MB per 1000 iterations) and the drift it implies over the measured span; the soak
  passes when that drift is below :data:`MEMORY_DRIFT_MB` (10 MB: a leak of 100 bytes per CMA
  generation over 10⁵ generations; the steady-state noise of the allocator measured here is a
  few MB). The count of live JAX arrays (``jax.live_arrays()``) is recorded beside it (a leak of
  device buffers shows there first).

Results are merged into an existing report by soak name (each record keeps its own commit and
scale), so the soaks can be run one at a time; the figure is redrawn from the merged report.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import datetime
import json
import logging
import math
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("JAX_PLATFORMS", "cpu")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from mpjax.host import jsonio  # noqa: E402
from mpjax.host.bench import commit, device, versions  # noqa: E402

SOAKS = ("cmaes", "aico", "cgb", "rollout")
ITERATIONS = {"cmaes": 100_000, "aico": 10_000, "cgb": 10_000, "rollout": 1_000_000}  # issue 26 item 4
PER_CALL = {"cmaes": 1000, "aico": 100, "cgb": 100, "rollout": 20_000}
UNITS = {"cmaes": "generations", "aico": "solves", "cgb": "decisions", "rollout": "episodes"}
MIN_CALLS = 4
WARMUP_FRACTION = 0.2
MEMORY_DRIFT_MB = 10.0
COMPILING = "Compiling "  # the record jax_log_compiles writes for each XLA compilation
BACKEND_COMPILE_EVENT = "/jax/core/compile/backend_compile_duration"


# ---------------------------------------------------------------------------------------
# Measurement helpers (tests/reliability/test_soak.py)


def rss_mb() -> float:
    """The resident set size of this process in MB (``/proc/self/statm``; 0 where it is absent)."""
    try:
        pages = int(Path("/proc/self/statm").read_text().split()[1])
    except (OSError, IndexError, ValueError):
        return 0.0
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


_BACKEND_COMPILES = [0]  # jax.monitoring listeners cannot be removed: one, registered once, counts


def _on_event(event: str, duration: float, **kwargs: Any) -> None:
    if event == BACKEND_COMPILE_EVENT:
        _BACKEND_COMPILES[0] += 1


_LISTENING = [False]


class CompileCounter(logging.Handler):
    """Counts XLA compilations while active (``with CompileCounter() as c: ...; c.count``).

    ``count``: the "Compiling ..." records of ``jax_log_compiles`` (switched on while active);
    ``backend``: ``jax.monitoring``'s backend-compile events in the same span. The compile records
    are kept off stderr; other records of the ``jax`` logger pass to ``stream``.
    """

    def __init__(self, stream=None):
        super().__init__(level=logging.DEBUG)
        self.count = 0
        self.names: list[str] = []
        self._backend0 = 0
        self._echo = logging.StreamHandler(stream or sys.stderr)
        self._saved: tuple | None = None

    @property
    def backend(self) -> int:
        return _BACKEND_COMPILES[0] - self._backend0

    def emit(self, record: logging.LogRecord) -> None:
        message = record.getMessage()
        if message.startswith(COMPILING):
            self.count += 1
            self.names.append(message[len(COMPILING) :].split(" with ")[0])
        elif record.levelno >= logging.WARNING and not message.startswith("Finished "):
            self._echo.emit(record)

    def __enter__(self) -> CompileCounter:
        if not _LISTENING[0]:
            jax.monitoring.register_event_duration_secs_listener(_on_event)
            _LISTENING[0] = True
        logger = logging.getLogger("jax")
        self._saved = (logger.propagate, logger.level, jax.config.jax_log_compiles)
        logger.addHandler(self)
        logger.propagate = False
        if logger.level == logging.NOTSET or logger.level > logging.WARNING:
            logger.setLevel(logging.WARNING)
        jax.config.update("jax_log_compiles", True)
        self._backend0 = _BACKEND_COMPILES[0]
        return self

    def __exit__(self, *exc: Any) -> None:
        logger = logging.getLogger("jax")
        logger.removeHandler(self)
        assert self._saved is not None
        logger.propagate, level, log_compiles = self._saved
        logger.setLevel(level)
        jax.config.update("jax_log_compiles", log_compiles)


def memory_fit(iterations, rss, warmup_fraction: float = WARMUP_FRACTION) -> dict:
    """The least-squares line RSS(iteration) after the warm-up, and the criterion.

    Args:
      iterations: (K,) iteration count after each call.
      rss: (K,) RSS in MB after each call.
      warmup_fraction: the share of the calls left out first (at least one call).

    Returns:
      dict: ``warmup_calls``, ``slope_mb_per_1000`` (MB per 1000 iterations), ``drift_mb`` (the
      slope times the post-warm-up span), ``delta_mb`` (last − first sample after the warm-up),
      ``rss_after_warmup_mb``, ``rss_last_mb``, ``rss_peak_mb``, ``threshold_mb`` and ``ok``
      (drift below :data:`MEMORY_DRIFT_MB`; None with fewer than 2 samples after the warm-up).
    """
    it, mb = np.asarray(iterations, np.float64), np.asarray(rss, np.float64)
    if it.shape != mb.shape or it.ndim != 1 or it.size == 0:
        raise ValueError(f"iterations {it.shape} and rss {mb.shape} must be matching non-empty vectors")
    skip = min(max(1, math.ceil(warmup_fraction * it.size)), it.size - 1) if it.size > 1 else 0
    x, y = it[skip:], mb[skip:]
    out: dict[str, Any] = {
        "warmup_calls": skip,
        "rss_after_warmup_mb": float(y[0]),
        "rss_last_mb": float(mb[-1]),
        "rss_peak_mb": float(mb.max()),
        "delta_mb": float(y[-1] - y[0]),
        "threshold_mb": MEMORY_DRIFT_MB,
    }
    if x.size < 2 or x[-1] == x[0]:
        return out | {"slope_mb_per_1000": None, "drift_mb": None, "ok": None}
    slope = float(np.polyfit(x, y, 1)[0])
    drift = slope * float(x[-1] - x[0])
    return out | {"slope_mb_per_1000": 1000 * slope, "drift_mb": drift, "ok": bool(drift < MEMORY_DRIFT_MB)}


def nan_inf_in(tree) -> tuple[jax.Array, jax.Array]:
    """Inside a jitted call: (NaN count, ±inf count) over the float leaves of ``tree``."""
    floats = [x for x in jax.tree.leaves(tree) if jnp.issubdtype(jnp.result_type(x), jnp.inexact)]
    nan = sum((jnp.sum(jnp.isnan(x)) for x in floats), jnp.zeros((), jnp.int32))
    inf = sum((jnp.sum(jnp.isinf(x)) for x in floats), jnp.zeros((), jnp.int32))
    return nan, inf


_nan_inf = jax.jit(nan_inf_in)


def nan_inf(tree) -> tuple[int, int]:
    """(NaN count, ±inf count) over every float leaf of ``tree`` (one jitted reduction per tree structure)."""
    nan, inf = _nan_inf(tree)
    return int(nan), int(inf)


# ---------------------------------------------------------------------------------------
# The soaks: each returns (description, calls, per_call, call(i) -> stats dict)


@dataclasses.dataclass
class Soak:
    """One soak: ``call(i)`` runs call i (of ``calls``, ``per_call`` iterations each) to completion
    and returns its host-side stats: ``nan``, ``inf``, ``inf_flagged`` (infinities the library marks
    on purpose) and the soak's own figures."""

    name: str
    description: str
    calls: int
    per_call: int
    call: Callable[[int], dict]
    context: Callable[[], contextlib.AbstractContextManager] = contextlib.nullcontext
    summary: Callable[[list[dict]], dict] = lambda stats: {}


def sizes(name: str, scale: float) -> tuple[int, int]:
    """(calls, iterations per call) of soak ``name`` at ``scale``."""
    total = max(1, round(ITERATIONS[name] * scale))
    per_call = max(1, min(PER_CALL[name], math.ceil(total / MIN_CALLS)))
    return math.ceil(total / per_call), per_call


def cmaes_soak(scale: float, seed: int) -> Soak:
    from mpjax.search import base, cmaes

    n = 70
    calls, per_call = sizes("cmaes", scale)
    rng = np.random.default_rng(seed)
    rotation = jnp.asarray(np.linalg.qr(rng.standard_normal((n, n)))[0], jnp.float32)
    optimum = jnp.asarray(rng.uniform(-1.0, 1.0, n), jnp.float32)
    weights = jnp.asarray(10.0 ** (6.0 * np.arange(n) / (n - 1)), jnp.float32)

    def ellipsoid(x):  # (λ, n) -> (λ,)
        z = (x - optimum) @ rotation.T
        return jnp.sum(weights * z * z, axis=-1)

    method = base.METHODS.get("cmaes")
    config = cmaes.Config(n=n)
    params = cmaes.default_params(config, sigma0=0.5)

    def evaluate(key, samples):
        return ellipsoid(samples)

    @jax.jit
    def chunk(carry, key):
        def step(carry, key):
            return base.generation(key, method, evaluate, config, params, carry)

        carry, metrics = jax.lax.scan(step, carry, jax.random.split(key, per_call))
        summary = {
            "sigma": metrics["sigma"][-1],
            "sigma_min": jnp.min(metrics["sigma"]),
            "sigma_max": jnp.max(metrics["sigma"]),
            "best_f": carry.best_f,
            "f_mean": ellipsoid(carry.state.mean[None])[0],
            "condition": metrics["condition"][-1],
            "flat_fitness": jnp.sum(metrics["flat_fitness"]),
            "rejected": jnp.sum(metrics["rejected"]),
            "nonfinite_costs": jnp.sum(metrics["nonfinite"]),
        }
        return carry, summary, nan_inf_in((carry, metrics))

    k_init, key = jax.random.split(jax.random.PRNGKey(seed))
    state = {"carry": base.start(k_init, method, jnp.zeros(n, jnp.float32), config, params)}
    keys = jax.jit(lambda i: jax.random.fold_in(key, i))

    def call(i: int) -> dict:
        carry, summary, (nan, inf) = chunk(state["carry"], keys(i))
        state["carry"] = carry
        out = {k: float(v) for k, v in jax.device_get(summary).items()}
        return out | {"nan": int(nan), "inf": int(inf), "inf_flagged": 0}

    def summarize(stats: list[dict]) -> dict:
        sig = np.array([s["sigma"] for s in stats])
        first_flat = next((i for i, s in enumerate(stats) if s["flat_fitness"] > 0), None)
        return {
            "sigma_first_call": float(sig[0]),
            "sigma_last": float(sig[-1]),
            "sigma_min": float(min(s["sigma_min"] for s in stats)),
            "sigma_max_after_first_call": float(max(s["sigma_max"] for s in stats[1:])) if len(stats) > 1 else None,
            "best_f": float(stats[-1]["best_f"]),
            "f_mean_last": float(stats[-1]["f_mean"]),
            "flat_fitness_generations": int(sum(s["flat_fitness"] for s in stats)),
            "first_flat_fitness_call": first_flat,
            "rejected_updates": int(sum(s["rejected"] for s in stats)),
            "nonfinite_costs": int(sum(s["nonfinite_costs"] for s in stats)),
            "condition_last": float(stats[-1]["condition"]),
        }

    description = (
        f"CMA-ES n={n} λ={config.popsize} float32 σ₀=0.5 on a shifted rotated ellipsoid (condition 1e6), "
        f"one run without restarts, {per_call} generations per jitted scan of base.generation"
    )
    return Soak("cmaes", description, calls, per_call, call, summary=summarize)


def aico_soak(scale: float, seed: int) -> Soak:
    from benchmarks import aico as aico_bench
    from mpjax.planning import aico

    horizon = aico_bench.QUICK_HORIZON
    calls, per_call = sizes("aico", scale)
    x64 = jax.enable_x64(True)
    with x64:
        problem = aico_bench.Problem(horizon, "float64")
        params = aico.default_params(problem.x0.shape[0], damping=1.0, dtype=problem.dtype)
        params = params.replace(tolerance=jnp.asarray(1e-4, problem.dtype))
    config = aico.Config(max_iterations=100, rollout="linearized")
    n = problem.x0.shape[0] // 2
    key = jax.random.PRNGKey(seed)

    def solve_one(x0, g1):
        waypoints = jnp.stack([g1, jnp.zeros_like(g1)])
        xs = aico.straight_line(x0, waypoints, jnp.array([problem.k1, horizon]), horizon)
        us = jnp.zeros((horizon, problem.task.action_dim), problem.dtype)
        return aico.solve(config, params, problem.dynamics, problem.cost(g1), x0, xs, us, problem.limits)

    @jax.jit
    def chunk(i):
        k_push, k_via = jax.random.split(jax.random.fold_in(key, i))
        push = jax.random.uniform(k_push, (per_call, n), problem.dtype, 0.8, 1.2)
        x0 = jnp.concatenate([jnp.broadcast_to(problem.x0[:n], (per_call, n)), problem.x0[n:] * push], axis=1)
        spread = aico_bench.VIA_SPREAD
        q = jnp.asarray(aico_bench.Q_VIA, problem.dtype) + jax.random.uniform(
            k_via, (per_call, n), problem.dtype, -spread, spread
        )
        g1 = jnp.concatenate([q, jnp.zeros_like(q)], axis=1)
        plans = aico.map_problems(lambda p: solve_one(*p), (x0, g1))
        outputs = (plans.controller, plans.states, plans.controls, plans.cost)
        outputs += (plans.executed_states, plans.executed_cost)
        summary = {
            "iterations_mean": jnp.mean(plans.iterations.astype(problem.dtype)),
            "iterations_max": jnp.max(plans.iterations),
            "converged": jnp.sum(plans.converged),
            "rejected_iterates": jnp.sum(plans.nonfinite),  # the plan's flag: an iterate was non-finite, rejected
            "cost_median": jnp.median(plans.cost),
            "executed_cost_median": jnp.median(plans.executed_cost),
        }
        return summary, nan_inf_in(outputs)

    def call(i: int) -> dict:
        summary, (nan, inf) = chunk(i)
        out = {k: float(v) for k, v in jax.device_get(summary).items()}
        return out | {"nan": int(nan), "inf": int(inf), "inf_flagged": 0}

    def summarize(stats: list[dict]) -> dict:
        return {
            "converged": int(sum(s["converged"] for s in stats)),
            "iterations_mean": float(np.mean([s["iterations_mean"] for s in stats])),
            "iterations_max": int(max(s["iterations_max"] for s in stats)),
            "rejected_iterates": int(sum(s["rejected_iterates"] for s in stats)),
            "cost_median": float(np.median([s["cost_median"] for s in stats])),
            "executed_cost_median": float(np.median([s["executed_cost_median"] for s in stats])),
        }

    description = (
        f"AICO (linearised, η=1, tol 1e-4, ≤100 iterations, float64) on benchmarks.aico's 4-link balancing "
        f"problem at T={horizon}, push velocity × U[0.8, 1.2] and via-point ± {aico_bench.VIA_SPREAD} per problem, "
        f"{per_call} problems per call through aico.map_problems"
    )
    return Soak("aico", description, calls, per_call, call, context=lambda: jax.enable_x64(True), summary=summarize)


def cgb_soak(scale: float, seed: int, capacity: int = 200) -> Soak:
    from mpjax.grasping import cgb
    from tasks import bandit_1d

    calls, per_call = sizes("cgb", scale)
    config = cgb.Config(n_dims=1, capacity=capacity)
    params = cgb.default_params(config, 0.0, 1.0, noise_var=0.1**2)
    family = bandit_1d.default_config()
    n_init = 4
    x0 = jnp.linspace(0.0, 1.0, n_init)[:, None]
    k_rounds, key = jax.random.split(jax.random.PRNGKey(seed))

    @jax.jit
    def start(key):
        k_fn, k_obs = jax.random.split(key)
        fn = bandit_1d.sample_function(k_fn, family)
        return cgb.init(config, params, x0, bandit_1d.observe(k_obs, family, fn, x0[:, 0])), fn

    @jax.jit
    def decide(key, state, fn):
        k_ask, k_pull = jax.random.split(key)
        action, info = cgb.ask(k_ask, config, params, state)
        reward = bandit_1d.observe(k_pull, family, fn, action[0])
        state = cgb.tell(config, params, state, action, reward)
        return state, action, reward, {k: info[k] for k in ("merit", "mean", "std", "n_maxima", "nonfinite")}

    @jax.jit
    def regret(fn, actions):  # the best expected reward of the function minus that of the actions
        grid = jnp.linspace(0.0, 1.0, 1025)
        return jnp.max(bandit_1d.expected_reward(family, fn, grid)) - bandit_1d.expected_reward(family, fn, actions)

    keys = jax.jit(lambda i, j: jax.random.fold_in(jax.random.fold_in(key, i), j))
    round_key = jax.jit(lambda r: jax.random.fold_in(k_rounds, r))
    loop: dict[str, Any] = {"round": 0, "count": capacity}  # full: the first decision starts a round

    def call(i: int) -> dict:
        nan = inf = nonfinite_merits = 0
        actions, rewards, counts = [], [], []
        for j in range(per_call):
            if loop["count"] >= capacity:  # the buffer is full: a new function, a new round
                loop["state"], loop["fn"] = start(round_key(loop["round"]))
                loop["round"] += 1
                loop["count"] = n_init
            state, action, reward, info = decide(keys(i, j), loop["state"], loop["fn"])
            loop["state"] = state
            loop["count"] += 1
            action, reward, info = jax.device_get((action, reward, info))
            for value in (action, reward, *info.values()):
                value = np.asarray(value, np.float64)
                nan, inf = nan + int(np.isnan(value).sum()), inf + int(np.isinf(value).sum())
            nonfinite_merits += int(info["nonfinite"])
            actions.append(float(action[0]))
            rewards.append(float(reward))
            counts.append(loop["count"])
        s_nan, s_inf = nan_inf(loop["state"])
        gap = regret(loop["fn"], jnp.asarray(actions[-10:]))  # the last ten decisions of the current round
        return {
            "nan": nan + s_nan,
            "inf": inf + s_inf,
            "inf_flagged": 0,
            "rounds": loop["round"],
            "n_last": counts[-1],
            "n_max": max(counts),
            "reward_mean": float(np.mean(rewards)),
            "regret_last10": float(jnp.mean(gap)),
            "nonfinite_merits": nonfinite_merits,
            "nonfinite_rewards": int(loop["state"].nonfinite),
        }

    def summarize(stats: list[dict]) -> dict:
        return {
            "rounds": stats[-1]["rounds"],
            "n_max": max(s["n_max"] for s in stats),
            "reward_mean": float(np.mean([s["reward_mean"] for s in stats])),
            "nonfinite_merits": int(sum(s["nonfinite_merits"] for s in stats)),
        }

    description = (
        f"CGB d=1 capacity {capacity} (σ_s²=0.1²) on bandit-1d functions: rounds of {n_init} equispaced starts then "
        f"one jitted ask→pull→tell call per decision until N={capacity}, a new function each round; "
        f"{per_call} decisions per sample"
    )
    return Soak("cgb", description, calls, per_call, call, summary=summarize)


def rollout_soak(scale: float, seed: int) -> Soak:
    from mpjax import policies
    from mpjax import rollout as ro
    from tasks import registry

    calls, per_call = sizes("rollout", scale)
    task = registry.make("balance-4link")
    params = policies.uniform_params(task)
    compiled = ro.compile_rollout(task, policies.uniform_random, record="summary", mesh=None)
    key = jax.random.PRNGKey(seed)
    episode_keys = jax.jit(lambda i: jax.random.split(jax.random.fold_in(key, i), per_call))

    @jax.jit
    def reduce(traj):
        summary = ro.summarize(traj)
        return summary, nan_inf_in(traj)

    def call(i: int) -> dict:
        traj = compiled(episode_keys(i), params)
        summary, (nan, inf) = reduce(traj)
        out = {k: float(v) for k, v in jax.device_get(summary).items()}
        return out | {"nan": int(nan), "inf": int(inf), "inf_flagged": int(out["nonfinite_count"])}

    def summarize(stats: list[dict]) -> dict:
        return {
            "episodes": int(sum(s["episodes"] for s in stats)),
            "nonfinite_episodes": int(sum(s["nonfinite_count"] for s in stats)),
            "return_mean": float(np.mean([s["return_mean"] for s in stats])),
            "length_mean": float(np.mean([s["length_mean"] for s in stats])),
            "terminated_rate": float(np.mean([s["terminated_rate"] for s in stats])),
        }

    description = (
        f"balance-4link (T={task.spec.horizon}) under uniform-random torques, record='summary', "
        f"{per_call} episodes per call of one compile_rollout program (early exit), then rollout.summarize"
    )
    return Soak("rollout", description, calls, per_call, call, summary=summarize)


BUILDERS = {"cmaes": cmaes_soak, "aico": aico_soak, "cgb": cgb_soak, "rollout": rollout_soak}


# ---------------------------------------------------------------------------------------
# Driver, report, figure


def drive(soak: Soak, log: Callable[[str], None] = lambda s: None) -> dict:
    """Run every call of ``soak``, counting compilations, NaN/inf and sampling memory after each."""
    samples: list[dict] = []
    stats: list[dict] = []
    rss0 = rss_mb()
    t0 = time.perf_counter()
    with soak.context(), CompileCounter() as counter:
        for i in range(soak.calls):
            c0, b0, t_call = counter.count, counter.backend, time.perf_counter()
            names0 = len(counter.names)
            out = soak.call(i)
            wall = time.perf_counter() - t_call
            stats.append(out)
            samples.append(
                {
                    "iteration": (i + 1) * soak.per_call,
                    "wall_s": round(wall, 4),
                    "rss_mb": round(rss_mb(), 2),
                    "live_arrays": len(jax.live_arrays()),
                    "compiles": counter.count - c0,
                    "backend_compiles": counter.backend - b0,
                    "nan": out["nan"],
                    "inf": out["inf"],
                }
            )
            if i > 0 and counter.count > c0:
                log(f"  {soak.name}: call {i} compiled {counter.names[names0:]}")
            if i == 0 or (i + 1) % max(1, soak.calls // 10) == 0 or i == soak.calls - 1:
                log(
                    f"  {soak.name}: {samples[-1]['iteration']:>9d} {UNITS[soak.name]}  {wall:7.2f} s/call  "
                    f"RSS {samples[-1]['rss_mb']:8.1f} MB  compiles {samples[-1]['compiles']}  "
                    f"NaN {out['nan']} inf {out['inf']}"
                )
        after = counter.names[samples[0]["compiles"] :]
    wall_s = time.perf_counter() - t0
    memory = memory_fit([s["iteration"] for s in samples], [s["rss_mb"] for s in samples])
    nan = sum(s["nan"] for s in stats)
    inf = sum(s["inf"] for s in stats)
    flagged = sum(s["inf_flagged"] for s in stats)
    compiles_after = sum(s["compiles"] for s in samples[1:])
    record = {
        "description": soak.description,
        "unit": UNITS[soak.name],
        "iterations": soak.calls * soak.per_call,
        "calls": soak.calls,
        "per_call": soak.per_call,
        "wall_s": round(wall_s, 2),
        "first_call_s": samples[0]["wall_s"],
        "steady_call_s": float(np.median([s["wall_s"] for s in samples[1:]])) if len(samples) > 1 else None,
        "rss_before_mb": round(rss0, 2),
        "compiles_first_call": samples[0]["compiles"],
        "compiles_after_first_call": compiles_after,
        "backend_compiles_after_first_call": sum(s["backend_compiles"] for s in samples[1:]),
        "compiled_after_first_call": after[:20],
        "nan": nan,
        "inf": inf,
        "inf_flagged_by_library": flagged,
        "live_arrays_first": samples[0]["live_arrays"],
        "live_arrays_last": samples[-1]["live_arrays"],
        "memory": memory,
        "summary": soak.summary(stats),
        "samples": samples,
        "passed": {
            "no_nan": nan == 0 and inf == flagged,
            "no_recompilation": compiles_after == 0,
            "memory_flat": memory["ok"],
        },
    }
    record["ok"] = all(v is not False for v in record["passed"].values())
    return record


def plot(report: dict, path: Path) -> Path:
    """RSS against iteration, one panel per soak, the warm-up shaded and the fitted line drawn."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [n for n in SOAKS if n in report["soaks"]]
    fig, axes = plt.subplots(1, max(1, len(names)), figsize=(4.2 * max(1, len(names)), 3.6), squeeze=False)
    for ax, name in zip(axes[0], names, strict=False):
        r = report["soaks"][name]
        it = np.array([s["iteration"] for s in r["samples"]], np.float64)
        mb = np.array([s["rss_mb"] for s in r["samples"]])
        m = r["memory"]
        skip = m["warmup_calls"]
        ax.plot(it, mb, ".-", color="tab:blue", lw=1, ms=3, label="RSS after each call")
        if skip:
            ax.axvspan(0, it[skip - 1], color="0.9", label="warm-up")
        if m["slope_mb_per_1000"] is not None:
            x = it[skip:]
            y0 = np.polyval(np.polyfit(x, mb[skip:], 1), x)
            ax.plot(x, y0, "--", color="tab:red", lw=1.2, label=f"fit: {m['slope_mb_per_1000']:+.3g} MB/1000")
        ax.set_title(
            f"{name}: {r['iterations']:,} {r['unit']}\n"
            f"drift {m['drift_mb'] if m['drift_mb'] is None else round(m['drift_mb'], 2)} MB, "
            f"compiles after 1st call {r['compiles_after_first_call']}, NaN {r['nan']}",
            fontsize=9,
        )
        ax.set_xlabel(r["unit"])
        ax.set_ylabel("resident memory (MB)")
        lo, hi = mb.min(), mb.max()
        pad = max(5.0, 0.1 * (hi - lo))
        ax.set_ylim(lo - pad, hi + pad)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="lower right")
    fig.suptitle(f"soaks (issue 26 item 4), commit {report.get('commit', '?')[:12]}", fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--soaks", default=",".join(SOAKS), help=f"comma-separated, of {', '.join(SOAKS)}")
    parser.add_argument("--scale", type=float, default=1.0, help="multiplies the iterations (0.01: smoke, 10: long)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--fresh", action="store_true", help="drop the other soaks' records of an existing report")
    parser.add_argument("--out", default=str(ROOT / "results" / "reliability" / "soak.json"))
    parser.add_argument("--figure", default=None, help="the figure (default: the report's name with .png)")
    args = parser.parse_args(argv)
    names = [s for s in args.soaks.split(",") if s]
    unknown = [s for s in names if s not in SOAKS]
    if unknown or not names:
        parser.error(f"--soaks={args.soaks!r}: unknown {unknown}; valid: {', '.join(SOAKS)}")
    if not (math.isfinite(args.scale) and args.scale > 0):
        parser.error(f"--scale={args.scale!r} must be a positive number")
    out = Path(args.out)
    figure = Path(args.figure) if args.figure else out.with_suffix(".png")
    report = json.loads(out.read_text()) if out.exists() and not args.fresh else {"soaks": {}}
    meta = {
        "commit": commit(),
        "versions": versions(),
        "device": device(),
    }

    def log(line: str) -> None:
        print(line, file=sys.stderr, flush=True)

    for name in names:
        soak = BUILDERS[name](args.scale, args.seed)
        log(f"{name}: {soak.calls} calls of {soak.per_call} {UNITS[name]} — {soak.description}")
        record = drive(soak, log)
        date = datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
        record |= {"scale": args.scale, "seed": args.seed, "commit": meta["commit"], "date": date}
        record["command"] = "python scripts/soak.py " + " ".join(argv if argv is not None else sys.argv[1:])
        report["soaks"][name] = record
        m = record["memory"]
        log(
            f"{name}: {record['iterations']} {record['unit']} in {record['wall_s']} s; compiles after the first call "
            f"{record['compiles_after_first_call']}; NaN {record['nan']}, inf {record['inf']}; RSS slope "
            f"{m['slope_mb_per_1000']} MB/1000, drift {m['drift_mb']} MB; ok {record['ok']}"
        )
        report |= {
            "what": "soaks (issue 26 item 4): NaN, recompilation and resident-memory growth over long runs",
            "criteria": {
                "nan": "no NaN in any output; infinities only where the library flags them",
                "recompilation": "no XLA compilation after the first call (jax_log_compiles records)",
                "memory": f"fitted RSS drift after the warm-up ({WARMUP_FRACTION:.0%} of the calls) < "
                f"{MEMORY_DRIFT_MB} MB",
            },
            **meta,
        }
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(jsonio.dumps(report, indent=2) + "\n")  # after each soak: a stopped run keeps the others
        plot(report, figure)
    log(f"wrote {out} and {figure}")
    return 0 if all(report["soaks"][n]["ok"] for n in names) else 1


if __name__ == "__main__":
    sys.exit(main())
