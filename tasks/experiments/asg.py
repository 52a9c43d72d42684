"""Reproduction ``asg``: RL with local controllers and adaptive state graphs (thesis Ch. 3).

Parts (``mpjax reproduce asg-<part>`` runs one):

* ``prediction`` — Fig. 3.3: the static puddle world with 600 uniformly sampled nodes, edge
  rewards initialised to the local controllers' time costs, greedy episodes (ε = 0: the
  optimistic time-cost estimates drive the exploration) on a graph that does not grow: how
  many edges must an agent visit before its greedy policy is optimal, with and without reward
  prediction. The full mode repeats it with ε-greedy episodes (ε = 0.1, the refinement phase's
  online experience) to show how much the ratio depends on the exploration. *Optimal*: the
  greedy return is within 2 % of the graph's optimum (value iteration with every edge's true
  reward). Pessimistic predictions can leave a greedy agent on a near-optimal path for good, so
  the fraction of trials that find it and the exact optimum are reported apart.
* ``puddle`` — Figs. 3.4–3.5: ASG against prioritized sweeping (PS) on 35×35 and 50×50 grids on
  ``puddle-maze``; the greedy return against training (interaction) time; the time refinement
  starts; the final node count; graph pictures after 20 and 65 episodes and at the end.
* ``arm`` — Fig. 3.7: ASG against PS 10×20×20 and 20×40×40 on ``arm3-reach``; the route of the
  final greedy policy (through the narrow passage or around the obstacle).
* ``dynamic`` — Fig. 3.8: ASG against RBF value-function approximation (20×10 and 10×7 centres
  per position / velocity dimension) on ``puddle-4d``; PS on a 10⁴-cell grid with the same
  budget, where the thesis says it "did not find satisfactory results in reasonable time".

Measures. Every method's greedy policy is evaluated on the true system from the start: ASG after
every episode (:func:`mpjax.graphs.asg.evaluate`), PS and RBF every ``eval_every_s`` seconds of
interaction. A greedy run that does not reach the goal scores ``min(return, fail)`` with
``fail`` = −(the discrete task's horizon in seconds) (the cost of a time-out). Curves are put on
a common time grid (the last evaluation at or before t) and averaged over trials. *Reasonable
performance* (the thesis' word, Fig. 3.5) is a greedy return within 25 % of the task's reference
optimum (``reference_return``; for ``puddle-4d``, within 25 % of the best final return of all
methods); "time to reasonable" is the first grid time at which the trial-mean curve gets there.

Bands were set before the runs: "around 50 %" is ±0.15; "approximately 700 s" and "about 1200
nodes" are ±30 % (they depend on our world's scale, which the thesis does not give); "slightly
outperforms" and "converges faster and better" are orderings; "similar quality" is within 25 %.

Which claims depend on our choices (module docstrings of ``tasks/puddle_maze.py``,
``tasks/arm3.py``, ``tasks/puddle_dynamic.py`` and :mod:`mpjax.graphs.asg`): the refinement start
and the node count depend on the arena's size, the robot's speed and the successor step (1 m of
a 10 m arena); the prediction ratio on ε_s, ε_t, β, w₀, θ_max and the 600-node graph's
neighbourhood; the comparisons on the baselines' constants (PS's K = 10 backups a step, RBF's
step size), all documented where they are set.

Checkpoints: every method's trials run through :mod:`mpjax.host.runloop` under
``runs/reproduce/asg/<part>/<method>/<code id>/`` and resume after an interruption.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from mpjax.graphs import asg
from mpjax.graphs import graph as G
from mpjax.graphs import prediction as P
from mpjax.host import runloop
from mpjax.host.bench import code_id, commit
from mpjax.host.claims import AtMost, ClaimSpec, Holds, Ordering, Within, evaluate, table
from mpjax.host.report import Report
from mpjax.value import prioritized_sweeping, rbf_td
from tasks.experiments import Experiment, ExperimentArgs, RunsPath, register

NAME = "asg"
PARTS = ("prediction", "puddle", "arm", "dynamic")
RUNS = RunsPath(NAME)  # under runs_root(): runs/reproduce, or the --out of `mpjax reproduce`
REASONABLE = 1.25  # "reasonable performance": within 25 % of the reference optimum
OPTIMAL_TOL = 0.02  # Fig. 3.3's "optimal policy": within 2 % of the graph optimum
GRID_POINTS = 121


@dataclasses.dataclass(frozen=True)
class World:
    """One task of the comparison: its ASG setting and its baselines.

    Attributes:
      task: registered task name; module: the task module (``graph_problem``, ``discrete_actions``,
        ``reference_return``).
      asg: the learner's config; episodes: ASG episodes per trial (full, quick).
      budget_s: the interaction budget of every method (full, quick), s.
      eval_every_s: the baselines' evaluation interval (full, quick), s.
      baselines: (label, "ps" | "rbf", grid or centres).
    """

    task: str
    module: Any
    asg: asg.ASGConfig
    quick_asg: asg.ASGConfig
    episodes: tuple[int, int]
    budget_s: tuple[float, float]
    eval_every_s: tuple[float, float]
    baselines: tuple[tuple[str, str, tuple[int, ...]], ...]


@dataclasses.dataclass(frozen=True)
class Mode:
    name: str
    quick: bool
    trials: int
    ablation_nodes: int
    ablation_episodes: int

    @property
    def index(self) -> int:
        return 1 if self.quick else 0


FULL = Mode("full", quick=False, trials=5, ablation_nodes=600, ablation_episodes=400)
QUICK = Mode("quick", quick=True, trials=1, ablation_nodes=600, ablation_episodes=160)


def _config(
    max_nodes: int,
    neighbours: int,
    radius: float,
    theta: float,
    eps: float,
    episode_time: float,
    max_steps: int,
    r_goal: float = 0.0,
) -> asg.ASGConfig:
    """The learner's constants for a world whose successor step is ``2 theta`` (metric units): θ_min
    half a step, edges to the ``neighbours`` nearest nodes within ``radius``, ε_s = ε_t = ``eps``,
    the exploration score's optimism margin ``r_goal``."""
    return asg.ASGConfig(
        graph=G.GraphConfig(
            max_nodes=max_nodes,
            max_edges=max_nodes * 2 * neighbours + 1024,
            max_neighbours=neighbours,
            connect_radius=radius,
        ),
        prediction=P.PredictionConfig(eps_start=eps, eps_target=eps, max_candidates=96),
        queue_size=4096,
        top_k=4,
        theta_min=theta,
        r_goal=r_goal,
        episode_time=episode_time,
        max_steps=max_steps,
        epsilon=0.1,
        refine_every=2,
        refine_nodes=20,
        refine_temperature=0.05,
        theta_refine=theta / 5,
        eval_edges=400,
    )


def _worlds() -> dict[str, World]:
    from tasks import arm3, puddle_dynamic, puddle_maze

    return {
        # successors 1 m apart (τ = 1 s at 1 m/s) in the 10 m arena
        "puddle": World(
            task="puddle-maze",
            module=puddle_maze,
            # r_goal = 10 (half the optimal route's cost): with r_goal = 0, 2 of 5 full trials ended
            # exploration on a route across band 2 (−53) and refinement, which works along the
            # best path, never found the gap (commit d9edd4f35747, BENCHMARKS/report notes)
            asg=_config(1536, 14, 1.5, 0.5, 0.5, 300.0, 600, r_goal=10.0),
            quick_asg=_config(512, 14, 1.5, 0.5, 0.5, 300.0, 600, r_goal=10.0),
            episodes=(300, 32),
            budget_s=(12000.0, 1500.0),
            eval_every_s=(200.0, 50.0),
            baselines=(("PS 35x35", "ps", (35, 35)), ("PS 50x50", "ps", (50, 50))),
        ),
        # successors up to 0.5 rad per joint (τ = 0.5 s at 1 rad/s)
        "arm": World(
            task="arm3-reach",
            module=arm3,
            asg=_config(2048, 16, 0.9, 0.3, 0.3, 120.0, 600),
            quick_asg=_config(512, 16, 0.9, 0.3, 0.3, 120.0, 600),
            episodes=(200, 14),
            budget_s=(3000.0, 600.0),
            eval_every_s=(50.0, 25.0),
            baselines=(("PS 10x20x20", "ps", (10, 20, 20)), ("PS 20x40x40", "ps", (20, 40, 40))),
        ),
        # successors Δv = 0.5 m/s = 1 metric unit (τ = 0.5 s at 1 m/s²), scale (1, 1, 0.5, 0.5)
        "dynamic": World(
            task="puddle-4d",
            module=puddle_dynamic,
            asg=_config(2048, 16, 1.2, 0.4, 0.4, 30.0, 300),
            quick_asg=_config(512, 16, 1.2, 0.4, 0.4, 30.0, 300),
            episodes=(200, 16),
            budget_s=(3000.0, 600.0),
            eval_every_s=(50.0, 25.0),
            baselines=(
                ("RBF 20x10", "rbf", (20, 20, 10, 10)),
                ("RBF 10x7", "rbf", (10, 10, 7, 7)),
                ("PS 10x10x10x10", "ps", (10, 10, 10, 10)),
            ),
        ),
    }


# ---------------------------------------------------------------------------------------------
# Running ASG trials (vmapped over trials, one episode per host step, checkpointed)


def _run_dir(*parts: str) -> Path:
    return RUNS.joinpath(*parts, code_id())


def learn_asg(
    problem,
    config: asg.ASGConfig,
    trials: int,
    episodes: int,
    seed: int,
    run_dir: Path,
    init_fn=None,
    snapshots: tuple[int, ...] = (),
    chunk: int | None = None,
    stop=None,
    vmap_trials: bool = False,
) -> dict:
    """Run ``trials`` ASG trials of up to ``episodes`` episodes (vmapped); resumable from ``run_dir``.

    With ``chunk`` and ``stop`` (a predicate of the metrics so far, arrays (episodes, trials)) the
    run goes ``chunk`` episodes at a time and ends early once ``stop`` holds. Returns the
    per-episode metrics as arrays (episodes, trials), the final state, graph snapshots of trial 0
    after the episodes named in ``snapshots`` (a snapshot is stored beside the checkpoints, so a
    resumed run keeps it) and the wall time.

    Trials run one after the other through one compiled episode (``vmap_trials=False``) or as one
    vmapped call: under ``vmap`` every ``lax.cond`` of a transition evaluates both branches (node
    insertion and the prediction updates included), which costs more than it vectorises on a CPU.
    Both give the same numbers (tests/graphs/test_asg.py).
    """
    init_fn = init_fn or (lambda: asg.init(problem, config))
    state0 = jax.tree.map(lambda a: jnp.stack([a] * trials), init_fn())
    if vmap_trials:
        step = jax.jit(jax.vmap(asg.episode, (0, 0, None, None)), static_argnums=3)
    else:
        single = asg.jit_episode

        def step(states, keys, problem, config):
            outs = [single(jax.tree.map(lambda a, i=i: a[i], states), keys[i], problem, config) for i in range(trials)]
            return jax.tree.map(lambda *a: jnp.stack(a), *outs)

    run_dir.mkdir(parents=True, exist_ok=True)

    def tracked(state, key):
        state, metrics = step(state, jax.random.split(key, trials), problem, config)
        done = int(np.asarray(state.episodes)[0])
        if done in snapshots:  # stored beside the checkpoints: a resumed run keeps it
            g = jax.tree.map(lambda a: np.asarray(a[0]), state.graph)
            np.savez(run_dir / f"graph-{done}.npz", **_graph_arrays(g))
        return state, metrics

    run_config = {"trials": trials, "seed": seed, "commit": commit(), "config": repr(config)}
    t0 = time.perf_counter()
    target, chunk = 0, chunk or episodes
    while True:
        target = min(episodes, target + chunk)
        options = runloop.RunOptions(
            run_dir=run_dir,
            iterations=target,
            checkpoint_every=10,
            resume=True,
            progress=False,
            cost_key=None,
            steps_key=None,
        )
        result = runloop.run(jax.random.PRNGKey(seed), tracked, state0, options, config=run_config)
        if len(result.history) != target:
            raise RuntimeError(
                f"{run_dir}: {len(result.history)} logged episodes for {target}; delete it to start afresh"
            )
        keys = [k for k in result.history[0] if k != "iteration"]
        metrics = {k: np.asarray([np.broadcast_to(r[k], (trials,)) for r in result.history], float) for k in keys}
        if target >= episodes or (stop is not None and stop(metrics)):
            break
    wall = time.perf_counter() - t0
    snaps = {}
    for e in snapshots:
        path = run_dir / f"graph-{e}.npz"
        if path.exists():
            snaps[e] = dict(np.load(path))
    final = jax.tree.map(lambda a: np.asarray(a[0]), result.state.graph)
    snaps["final"] = _graph_arrays(final)
    return {"metrics": metrics, "state": result.state, "snapshots": snaps, "wall_s": wall}


def _graph_arrays(g) -> dict[str, np.ndarray]:
    v, _, _ = G.value_iteration(jax.tree.map(jnp.asarray, g))
    edges, length = G.greedy_path(jax.tree.map(jnp.asarray, g), v, 400)
    path = np.asarray(edges)[: int(length)]
    n = int(g.n_nodes)
    valid = np.asarray(g.edge_valid)
    return {
        "x": np.asarray(g.x)[:n],
        "src": np.asarray(g.src)[valid],
        "dst": np.asarray(g.dst)[valid],
        "path": np.concatenate([np.asarray(g.src)[path[:1]], np.asarray(g.dst)[path]]).astype(int),
    }


# ---------------------------------------------------------------------------------------------
# Curves


def fail_return(task) -> float:
    """The score of a greedy run that does not reach the goal: −(the discrete horizon in seconds)."""
    return -float(task.config.horizon * task.config.dt)


def on_grid(times: np.ndarray, values: np.ndarray, grid: np.ndarray, fail: float) -> np.ndarray:
    """(trials, G) the last value at or before each grid time (``fail`` before the first), per trial.

    Args: times, values: (trials, n) per-trial evaluation times (increasing) and returns.
    """
    out = np.full((times.shape[0], grid.shape[0]), fail)
    for i in range(times.shape[0]):
        idx = np.searchsorted(times[i], grid, side="right") - 1
        out[i] = np.where(idx >= 0, values[i][np.clip(idx, 0, None)], fail)
    return out


def first_time(grid: np.ndarray, curve: np.ndarray, threshold: float) -> float:
    """The first grid time where the curve reaches ``threshold`` (inf if never)."""
    hit = np.nonzero(curve >= threshold)[0]
    return float(grid[hit[0]]) if hit.size else float("inf")


def _nanmean(values) -> float:
    """The mean of the finite values (NaN if none)."""
    finite = [float(v) for v in values if np.isfinite(v)]
    return float(np.mean(finite)) if finite else float("nan")


def _scored(returns: np.ndarray, reached: np.ndarray, fail: float) -> np.ndarray:
    return np.where(reached > 0, returns, np.minimum(returns, fail))


# ---------------------------------------------------------------------------------------------
# Part "prediction" (Fig. 3.3)


def run_prediction(mode: Mode, seed: int) -> tuple[dict, dict, dict]:
    from tasks import puddle_maze, registry

    task = registry.make("puddle-maze")
    problem = puddle_maze.graph_problem(task)
    n = mode.ablation_nodes
    # 1 m edges among 600 nodes (mean spacing 0.41 m); fewer nodes reach as many neighbours
    gcfg = G.GraphConfig(
        max_nodes=n + 2, max_edges=(n + 2) * 24, max_neighbours=12, connect_radius=float(np.sqrt(600 / n))
    )
    build = jax.jit(G.from_nodes, static_argnums=(1,))
    execute = jax.jit(jax.vmap(problem.execute))
    graphs, optimum = [], []
    for trial in range(mode.trials):
        nodes = jax.random.uniform(jax.random.PRNGKey(1000 * seed + trial), (n, 2), task.dtype, 0.0, 10.0)
        graph = build(problem, gcfg, nodes, 0.1)
        true = execute(graph.x[graph.src], graph.ctrl, graph.duration).reward
        graphs.append(graph)
        optimum.append(
            float(G.value_iteration(graph.replace(reward=jnp.where(graph.edge_valid, true, 0.0)))[0][G.START])
        )
    # the greedy agent (ε = 0) is the claim's; the ε-greedy one (ε = 0.1, the refinement phase's
    # online experience, §3.3.2) shows how the ratio depends on exploration (full mode only)
    results, rows, curves = _ablation(problem, gcfg, graphs, optimum, mode, seed, 0.0)
    data = {"trials": rows, "optimum": optimum, "curves": curves, "nodes": n}
    if not mode.quick:
        results["eps_greedy"], data["eps_greedy_trials"], _ = _ablation(problem, gcfg, graphs, optimum, mode, seed, 0.1)
    return results, {"fig3_3_prediction": _fig_prediction(curves, optimum[0])}, data


def _ablation(problem, gcfg, graphs, optimum, mode: Mode, seed: int, epsilon: float):
    rows: dict[str, list] = {"prediction": [], "no prediction": []}
    curves = {}
    for trial, (graph, v_star) in enumerate(zip(graphs, optimum, strict=True)):
        for label, enabled in (("prediction", True), ("no prediction", False)):
            cfg = asg.ASGConfig(
                graph=gcfg,
                prediction=P.PredictionConfig(eps_start=0.5, eps_target=0.5, max_candidates=64, enabled=enabled),
                queue_size=8,
                top_k=1,
                episode_time=500.0,
                max_steps=400,
                epsilon=epsilon,
                refine_nodes=0,
            )

            # stop 20 episodes after the greedy policy first came within 2 % of the optimum
            def found(metrics, v_star=v_star):
                near = np.nonzero(metrics["greedy_return"][:, 0] >= v_star - OPTIMAL_TOL * abs(v_star))[0]
                return near.size > 0 and metrics["greedy_return"].shape[0] >= near[0] + 20

            out = learn_asg(
                problem,
                cfg,
                1,
                mode.ablation_episodes,
                seed + trial,
                _run_dir("prediction", f"eps{epsilon:g}", label.replace(" ", "-"), f"trial{trial}"),
                init_fn=lambda cfg=cfg, graph=graph: asg.init_from_graph(problem, cfg, graph),
                chunk=20,
                stop=found,
            )
            m = out["metrics"]
            ret, edges = m["greedy_return"][:, 0], m["visited_edges"][:, 0]
            near = np.nonzero(ret >= v_star - OPTIMAL_TOL * abs(v_star))[0]
            exact = np.nonzero(ret >= v_star - 1e-4 * abs(v_star))[0]
            rows[label].append(
                {
                    "edges_to_optimal": float(edges[near[0]]) if near.size else float("nan"),
                    "edges_to_exact": float(edges[exact[0]]) if exact.size else float("nan"),
                    "final_gap": float((v_star - ret[-1]) / abs(v_star)) if np.isfinite(v_star) else float("nan"),
                    "edges_total": float(edges[-1]),
                    "episodes": int(ret.shape[0]),
                }
            )
            if trial == 0:
                curves[label] = {"edges": edges.tolist(), "return": ret.tolist()}

    def mean(label, key):
        return _nanmean([r[key] for r in rows[label]])

    ratios = [
        p["edges_to_optimal"] / q["edges_to_optimal"]
        for p, q in zip(rows["prediction"], rows["no prediction"], strict=True)
    ]
    results = {
        "epsilon": epsilon,
        "edge_ratio": _nanmean(ratios),
        "ratios": ratios,
        "edges": {label: mean(label, "edges_to_optimal") for label in rows},
        "found": {label: float(np.mean([np.isfinite(r["edges_to_optimal"]) for r in rows[label]])) for label in rows},
        "exact_found": {
            label: float(np.mean([np.isfinite(r["edges_to_exact"]) for r in rows[label]])) for label in rows
        },
        "final_gap": {label: mean(label, "final_gap") for label in rows},
    }
    return results, rows, curves


# ---------------------------------------------------------------------------------------------
# Parts "puddle", "arm", "dynamic" (Figs. 3.4–3.8)


def _baseline(kind: str, shape, task, module, trials: int, budget: float, every: float, seed: int) -> dict:
    keys = jax.random.split(jax.random.PRNGKey(seed), trials)
    actions = module.discrete_actions(task)
    low, high = task.params.state_low, task.params.state_high
    t0 = time.perf_counter()
    if kind == "ps":
        res = prioritized_sweeping.run_seeds(
            keys, task, actions, low, high, shape, prioritized_sweeping.Config(), budget, every
        )
    else:
        res = rbf_td.run_seeds(keys, task, actions, low, high, shape, rbf_td.Config(), budget, every)
    jax.block_until_ready(res.greedy_return)
    return {
        "time": np.asarray(res.time_s, float),
        "return": np.asarray(res.greedy_return, float),
        "reached": np.asarray(res.reached_goal, float),
        "counts": {k: np.asarray(v)[:, -1].tolist() for k, v in res.counts.items()},
        "wall_s": time.perf_counter() - t0,
    }


def run_world(part: str, mode: Mode, seed: int) -> tuple[dict, dict, dict]:
    from tasks import registry

    world = _worlds()[part]
    task = registry.make(world.task)
    module = world.module
    problem = module.graph_problem(task)
    cfg = world.quick_asg if mode.quick else world.asg
    i = mode.index
    budget, every, episodes = world.budget_s[i], world.eval_every_s[i], world.episodes[i]
    fail = fail_return(task)
    grid = np.linspace(0.0, budget, GRID_POINTS)
    snapshots = (20, 65) if part == "puddle" else ()
    out = learn_asg(problem, cfg, mode.trials, episodes, seed, _run_dir(part, "ASG"), snapshots=snapshots)
    m = out["metrics"]
    asg_scores = _scored(m["greedy_return"].T, m["greedy_reached"].T, fail)
    curves = {"ASG": on_grid(m["train_time"].T, asg_scores, grid, fail)}
    walls = {"ASG": out["wall_s"]}
    counts: dict[str, Any] = {}
    for label, kind, shape in world.baselines:
        b = _baseline(kind, shape, task, module, mode.trials, budget, every, seed + 7)
        curves[label] = on_grid(b["time"], _scored(b["return"], b["reached"], fail), grid, fail)
        walls[label] = b["wall_s"]
        counts[label] = b["counts"]
    mean = {k: v.mean(0) for k, v in curves.items()}
    finals = {k: float(v[-1]) for k, v in mean.items()}
    # the maze's and the arm's references are shortest paths on fine grids of the same edges; the
    # 4-D world's is a continuous-time optimal-control solve (SLSQP) that no graph of bang-bang edges
    # between sampled states nor grid reaches, so there "reasonable" is relative to the best final return
    ref = float(module.reference_return(task))
    threshold = REASONABLE * (max(finals.values()) if part == "dynamic" else ref)
    reach = {k: first_time(grid, v, threshold) for k, v in mean.items()}
    refine = np.asarray(out["state"].refine_time, float)
    results = {
        "final": finals,
        "time_to_reasonable": reach,
        "reference": ref,
        "threshold": threshold,
        "refine_start_s": _nanmean(refine),
        "nodes": float(m["nodes"][-1].mean()),
        "max_nodes": float(m["nodes"][-1].max()),
        "asg_over_best_ps": finals["ASG"] - max(v for k, v in finals.items() if k.startswith("PS")),
    }
    if part == "arm":
        routes = [arm_route(task, _trial_path(out["state"], t)) for t in range(mode.trials)]
        results["routes"] = routes
        results["passage_fraction"] = float(np.mean([r == "passage" for r in routes]))
    figures = {f"{part}_curves": _fig_curves(part, grid, curves, ref, threshold)}
    if part in ("puddle",):
        figures["fig3_4_graphs"] = _fig_graphs(task, out["snapshots"])
    data = {
        "grid_s": grid.tolist(),
        "curves_mean": {k: v.tolist() for k, v in mean.items()},
        "asg_episodes": episodes,
        "asg_train_time_final": m["train_time"][-1].tolist(),
        "asg_counters": {k: m[k][-1].tolist() for k in (*asg.COUNTERS, "overflow")},
        "baseline_counts": counts,
        "wall_s": walls,
        "budget_s": budget,
        "fail_return": fail,
        "refine_start_s": refine.tolist(),
    }
    return results, figures, data


def _trial_path(state, trial: int) -> np.ndarray:
    """(k, d) the node states along trial ``trial``'s final greedy path."""
    g = jax.tree.map(lambda a: jnp.asarray(a[trial]), state.graph)
    v, _, _ = G.value_iteration(g)
    edges, length = G.greedy_path(g, v, 400)
    e = np.asarray(edges)[: int(length)]
    x = np.asarray(g.x)
    return np.concatenate([x[np.asarray(g.src)[e[:1]]], x[np.asarray(g.dst)[e]]])


def arm_route(task, path: np.ndarray, samples: int = 20) -> str:
    """``"passage"`` if a link of the arm crosses the narrow passage (the circle ``PASSAGE_PLUG``
    that closes it) anywhere along the joint-space path (k, 3), else ``"around"``."""
    from tasks import arm3

    if path.shape[0] < 2:
        return "none"
    plug = task.params.replace(obstacles=jnp.asarray([arm3.PASSAGE_PLUG], task.dtype))
    s = np.linspace(0.0, 1.0, samples)[:, None, None]
    states = (path[:-1][None] * (1 - s) + path[1:][None] * s).reshape(-1, path.shape[1])
    gap = np.asarray(jax.vmap(lambda q: arm3.clearance(plug, q))(jnp.asarray(states, task.dtype)))
    return "passage" if (gap < 0).any() else "around"


def bench_trial(quick: bool) -> dict:
    """One quick-mode ASG trial on ``puddle-maze`` without checkpoints (the benchmark's row)."""
    from tasks import puddle_maze, registry

    task = registry.make("puddle-maze")
    problem = puddle_maze.graph_problem(task)
    world = _worlds()["puddle"]
    cfg = world.quick_asg if quick else world.asg
    episodes = world.episodes[1 if quick else 0]
    step = asg.jit_episode
    state = asg.init(problem, cfg)
    for k in jax.random.split(jax.random.PRNGKey(0), episodes):
        state, metrics = step(state, k, problem, cfg)
    jax.block_until_ready(metrics)
    return {
        "episodes": episodes,
        "train_time_s": float(state.time),
        "nodes": int(state.graph.n_nodes),
        "transitions": int(state.transitions),
        "greedy_return": float(metrics["greedy_return"]),
    }


# ---------------------------------------------------------------------------------------------
# Claims


def _ordered(*names):
    return lambda r: {n: r["final"][n] for n in names}


def _reach(*names):
    return lambda r: {n: r["time_to_reasonable"][n] for n in names}


CLAIMS = {
    "prediction": table(
        ClaimSpec(
            "fig3.3-edge-ratio",
            "edges visited until the greedy policy is optimal, with / without reward prediction (Fig. 3.3; "
            "greedy agents, ε = 0; trials where both agents found it)",
            0.5,
            Within(abs=0.15),
            ours="edge_ratio",
        ),
        ClaimSpec(
            "fig3.3-found",
            "with reward prediction the agent finds the optimal policy (fraction of trials)",
            "finds it",
            Holds(lambda f: f >= 1.0),
            ours=("found", "prediction"),
        ),
        ClaimSpec(
            "fig3.3-edge-ratio-eps0.1",
            "… the same with ε-greedy episodes (ε = 0.1; trials where both agents found it)",
            0.5,
            Within(abs=0.15),
            ours=("eps_greedy", "edge_ratio"),
            when=lambda r: "eps_greedy" in r,
        ),
        ClaimSpec(
            "fig3.3-found-eps0.1",
            "… and finds the optimal policy with ε-greedy episodes (fraction of trials)",
            "finds it",
            Holds(lambda f: f >= 1.0),
            ours=("eps_greedy", "found", "prediction"),
            when=lambda r: "eps_greedy" in r,
        ),
        ClaimSpec(
            "fig3.3-fewer-edges",
            "reward prediction needs fewer visited edges",
            "fewer",
            Ordering(("no prediction", "prediction")),
            ours="edges",
        ),
    ),
    "puddle": table(
        ClaimSpec(
            "fig3.5-faster-than-ps35",
            "ASG reaches reasonable greedy performance before PS 35×35 (s)",
            "faster",
            Ordering(("PS 35x35", "ASG")),
            ours=_reach("ASG", "PS 35x35"),
        ),
        ClaimSpec(
            "fig3.5-refine-start",
            "refinement starts at about 700 s of interaction",
            700.0,
            Within(rel=0.3),
            ours="refine_start_s",
        ),
        ClaimSpec(
            "fig3.5-beats-ps50",
            "ASG ends slightly above PS 50×50 (final greedy return)",
            "slightly above",
            Ordering(("ASG", "PS 50x50")),
            ours=_ordered("ASG", "PS 50x50"),
        ),
        ClaimSpec("fig3.5-nodes", "final graph size (max. 1193 nodes)", 1193.0, Within(rel=0.3), ours="max_nodes"),
        ClaimSpec(
            "fig3.5-half-of-ps50",
            "fewer than half of PS 50×50's 2500 states",
            "< 1250",
            Holds(AtMost(1250.0, strict=True)),
            ours="max_nodes",
        ),
    ),
    "arm": table(
        ClaimSpec(
            "fig3.7-faster",
            "ASG reaches reasonable performance before both PS grids (s)",
            "faster",
            Ordering(("PS 10x20x20", "ASG"), relation=">"),
            ours=_reach("ASG", "PS 10x20x20"),
        ),
        ClaimSpec(
            "fig3.7-faster-fine",
            "… and before PS 20×40×40 (s)",
            "faster",
            Ordering(("PS 20x40x40", "ASG"), relation=">"),
            ours=_reach("ASG", "PS 20x40x40"),
        ),
        ClaimSpec(
            "fig3.7-better",
            "ASG ends with a better greedy return than both PS grids",
            "better",
            Ordering(("ASG", ("PS 10x20x20", "PS 20x40x40"))),
            ours=_ordered("ASG", "PS 10x20x20", "PS 20x40x40"),
        ),
        ClaimSpec(
            "fig3.7-passage",
            "the final greedy path goes through the narrow passage (fraction of trials)",
            "through the passage",
            Holds(lambda f: f >= 1.0),
            ours="passage_fraction",
            when=lambda r: "passage_fraction" in r,
        ),
    ),
    "dynamic": table(
        ClaimSpec(
            "fig3.8-faster",
            "ASG reaches reasonable performance much faster than RBF 20×10 and 10×7 (s)",
            "much faster",
            Ordering(("RBF 20x10", "ASG")),
            ours=_reach("ASG", "RBF 20x10"),
        ),
        ClaimSpec(
            "fig3.8-faster-coarse",
            "… and than RBF 10×7 (s)",
            "much faster",
            Ordering(("RBF 10x7", "ASG")),
            ours=_reach("ASG", "RBF 10x7"),
        ),
        ClaimSpec(
            "fig3.8-similar",
            "similar final quality: |ASG − best RBF| within 25 % of the best RBF",
            "similar",
            Holds(lambda v: v <= 0.25),
            ours=lambda r: (
                abs(r["final"]["ASG"] - max(r["final"]["RBF 20x10"], r["final"]["RBF 10x7"]))
                / abs(max(r["final"]["RBF 20x10"], r["final"]["RBF 10x7"]))
            ),
        ),
        ClaimSpec(
            "fig3.8-ps-fails",
            "PS (10⁴ cells) does not reach reasonable performance within the budget",
            "fails",
            Holds(lambda t: not np.isfinite(t)),
            ours=("time_to_reasonable", "PS 10x10x10x10"),
        ),
    ),
}


# ---------------------------------------------------------------------------------------------
# Figures


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _fig_prediction(curves: dict, optimum: float):
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 4))
    for label, c in curves.items():
        ax.plot(c["edges"], c["return"], label=f"{'With' if label == 'prediction' else 'Without'} prediction")
    ax.axhline(optimum, color="k", lw=0.8, ls="--", label="graph optimum")
    ax.set_xlabel("visited edges")
    ax.set_ylabel("greedy return")
    ax.set_ylim(max(min(min(c["return"]) for c in curves.values()), 4 * optimum), 0.9 * optimum)
    ax.legend(fontsize=8)
    ax.set_title("Fig. 3.3: reward prediction, 600 uniformly sampled nodes", fontsize=9)
    fig.tight_layout()
    return fig


def _fig_curves(part: str, grid, curves: dict, ref: float, threshold: float):
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.5, 4))
    for label, c in curves.items():
        ax.plot(grid, c.mean(0), label=label)
    ax.axhline(ref, color="k", lw=0.8, ls="--", label="reference optimum")
    ax.axhline(threshold, color="0.6", lw=0.8, ls=":", label="reasonable (25 %)")
    ax.set_xlabel("training time (s of interaction)")
    ax.set_ylabel("greedy return")
    low = min(float(c.mean(0).min()) for c in curves.values())
    ax.set_ylim(max(low, 5 * ref), 0.5 * ref if ref < 0 else 0)
    ax.legend(fontsize=8)
    ax.set_title(
        {
            "puddle": "Fig. 3.5: static puddle world",
            "arm": "Fig. 3.7: 3-link arm",
            "dynamic": "Fig. 3.8: dynamic puddle world",
        }[part],
        fontsize=9,
    )
    fig.tight_layout()
    return fig


def _fig_graphs(task, snapshots: dict):
    from tasks import puddle_maze

    plt = _plt()
    keys = [k for k in (20, 65, "final") if k in snapshots]
    fig, axes = plt.subplots(1, len(keys), figsize=(4.2 * len(keys), 4.2))
    axes = np.atleast_1d(axes)
    xs = np.linspace(0, 10, 200)
    xx, yy = np.meshgrid(xs, xs)
    rate = np.asarray(
        jax.vmap(jax.vmap(lambda x, y: puddle_maze.reward_rate(task.params, jnp.stack([x, y]))))(
            jnp.asarray(xx, task.dtype), jnp.asarray(yy, task.dtype)
        )
    )
    for ax, k in zip(axes, keys, strict=True):
        s = snapshots[k]
        ax.contourf(xx, yy, -rate, levels=12, cmap="Blues", alpha=0.6)
        x = s["x"]
        for a, b in zip(s["src"], s["dst"], strict=True):
            ax.plot(x[[a, b], 0], x[[a, b], 1], color="0.55", lw=0.2)
        ax.plot(x[:, 0], x[:, 1], ".", ms=2, color="k")
        p = s["path"]
        if p.size:
            ax.plot(x[p, 0], x[p, 1], "-", color="red", lw=1.5)
        ax.set_title(
            f"after {k} episodes ({x.shape[0]} nodes)" if k != "final" else f"after refinement ({x.shape[0]} nodes)",
            fontsize=9,
        )
        ax.set_aspect("equal")
        ax.set_xlim(0, 10)
        ax.set_ylim(0, 10)
    fig.tight_layout()
    return fig


# ---------------------------------------------------------------------------------------------
# Runner


def run_parts(args: ExperimentArgs, parts: tuple[str, ...] = PARTS, experiment: str = NAME) -> Report:
    mode = QUICK if args.quick else FULL
    if args.trials is not None:
        mode = dataclasses.replace(mode, trials=args.trials)
    claims, figures, data = [], {}, {"mode": mode.name, "parts": list(parts), "wall_s": {}}
    t0 = time.perf_counter()
    for p in parts:
        start = time.perf_counter()
        results, f, d = run_prediction(mode, args.seed) if p == "prediction" else run_world(p, mode, args.seed)
        claims += evaluate(CLAIMS[p], results)
        figures |= f
        data[p] = {"results": results, **d}
        data["wall_s"][p] = time.perf_counter() - start
    data["wall_s"]["total"] = time.perf_counter() - t0
    return Report(
        experiment=experiment, quick=mode.quick, claims=claims, summary_md=_summary(data), figures=figures, data=data
    )


def _summary(data: dict) -> str:
    lines = [f"Mode `{data['mode']}`; parts {', '.join(data['parts'])}."]
    if "prediction" in data:
        r = data["prediction"]["results"]
        lines.append(
            f"Fig. 3.3 ({data['prediction']['nodes']} nodes): edges to a policy within 2 % of the graph optimum "
            f"{r['edges']['prediction']:.0f} with and {r['edges']['no prediction']:.0f} without prediction "
            f"(ratio {r['edge_ratio']:.2f}); the exact optimum was found in "
            f"{100 * r['exact_found']['prediction']:.0f} % "
            f"/ {100 * r['exact_found']['no prediction']:.0f} % of the trials, mean final gap "
            f"{100 * r['final_gap']['prediction']:.1f} % / {100 * r['final_gap']['no prediction']:.1f} %."
        )
        if "eps_greedy" in r:
            e = r["eps_greedy"]
            lines.append(
                f"With ε-greedy episodes (ε = 0.1): {e['edges']['prediction']:.0f} and "
                f"{e['edges']['no prediction']:.0f} "
                f"edges (ratio {e['edge_ratio']:.2f}); found within 2 % in {100 * e['found']['prediction']:.0f} % / "
                f"{100 * e['found']['no prediction']:.0f} % of the trials. Greedy agents with prediction found it in "
                f"{100 * r['found']['prediction']:.0f} % of the trials: a pessimistic prediction on an edge of the "
                "optimal route (generalised from a puddle edge nearby) is never corrected by a greedy agent."
            )
    for part in ("puddle", "arm", "dynamic"):
        if part in data:
            r = data[part]["results"]
            finals = ", ".join(f"{k} {v:.2f}" for k, v in r["final"].items())
            reach = ", ".join(f"{k} {v:.0f} s" for k, v in r["time_to_reasonable"].items())
            lines.append(
                f"`{part}`: final greedy returns {finals} (reference optimum {r['reference']:.2f}); time to reasonable "
                f"(≥ {r['threshold']:.2f}): {reach}; refinement started at {r['refine_start_s']:.0f} s; "
                f"{r['nodes']:.0f} nodes (max {r['max_nodes']:.0f})."
            )
    lines.append("Wall times per part (s): " + ", ".join(f"{k} {v:.0f}" for k, v in data["wall_s"].items()))
    return "\n\n".join(lines)


def run(args: ExperimentArgs) -> Report:
    return run_parts(args)


def _part_runner(part: str):
    def run_part(args: ExperimentArgs) -> Report:
        return run_parts(args, (part,), experiment=f"{NAME}-{part}")

    return run_part


register(
    Experiment(
        name=NAME,
        description="adaptive state graphs: reward-prediction ablation, static puddle world vs prioritized "
        "sweeping, 3-link arm, dynamic puddle world vs RBF",
        run=run,
        source="thesis Ch. 3 §3.4–3.5 (Figs. 3.3–3.8)",
    )
)
for _part in PARTS:
    register(
        Experiment(
            name=f"{NAME}-{_part}",
            description=f"adaptive-state-graph reproduction, part {_part!r} only",
            run=_part_runner(_part),
            source="thesis Ch. 3 §3.4–3.5",
        )
    )
