"""Shared pieces of the thesis Ch. 8 reproductions: learners, the trial driver, learning curves.

A **learner** is a policy-search method with its evaluation: one generation (sample λ
parameter vectors, plan/track each, execute n noisy rollouts of each, compute the costs,
update) is :func:`mpjax.search.base.generation`, and :func:`learn` runs it for ``trials``
independent trials at once (``jit(vmap(generation))`` over the trials' carries): **one compiled
call per generation for all trials**. Generations are grouped in chunks of ``chunk`` per
host step (a ``lax.scan`` inside the call) and iterated by :mod:`mpjax.host.runloop`, which
logs every chunk and checkpoints the trials' state, so an interrupted reproduction resumes
where it stopped; the run directory is named after the commit, so a changed code base starts
afresh (uncommitted changes are part of the name). The learning curves are the metrics the run loop
returns (a resumed run's earlier chunks included), and so is its wall time: each process that
runs a part of it adds a segment (device, seconds) to ``wall.json`` in the run directory, and
``wall_s`` is their sum (``wall_segments`` the list: a study learned on a GPU over several calls
and finished on a CPU says so).
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from mpjax._struct import field_names
from mpjax.host import runloop
from mpjax.host.bench import code_id, commit, device
from mpjax.search import base
from tasks.experiments import RunsPath

RUNS = RunsPath()  # runs_root(): runs/reproduce, or the --out of `mpjax reproduce`


@dataclasses.dataclass(frozen=True)
class Learner:
    """A named policy-search setup.

    Attributes:
      name: label (``"PMP-CMA"``, ``"DMP-CMA"``, ``"DMP-PI2"``).
      method: registered search method (``"cmaes"`` or ``"pi2"``).
      n: search dimension.
      mean: (n,) initial mean.
      sigma0: CMA's initial step size (the thesis' exploration rate); unused by PI².
      evaluate: ``evaluate(key, samples (λ, n))`` as :func:`mpjax.search.base.generation` takes it.
      bounds: the search box.
      rollouts_per_sample: episodes behind one evaluation (the thesis' x-axis counts episodes).
      to_params: maps a search vector to the learned parameters (reporting).
    """

    name: str
    method: str
    n: int
    mean: Any
    sigma0: float
    evaluate: Callable
    bounds: base.Bounds | None
    rollouts_per_sample: int = 1
    popsize: int | None = None

    def setup(self):
        """``(method, config, params)`` from the search registry; ``sigma0`` sets the Params
        field of that name where the method has one (CMA-ES), and is unused otherwise (PI²)."""
        method = base.METHODS.get(self.method)
        config = method.config(n=self.n, popsize=self.popsize)
        params = method.default_params(config)
        if "sigma0" in field_names(params):
            params = base.params_with(params, sigma0=self.sigma0)
        return method, config, params


def run_id() -> str:
    """The run directory's last part: :func:`mpjax.host.bench.code_id` (the commit, and a hash of
    uncommitted changes: a changed code base starts afresh, the same code resumes)."""
    return code_id()


def generation_fn(learner: Learner):
    """``step(carries, keys) -> (carries, metrics)``: one generation of every trial (vmapped)."""
    method, config, params = learner.setup()

    def one(carry, key):
        return base.generation(key, method, learner.evaluate, config, params, carry, bounds=learner.bounds)

    return jax.vmap(one)


def run_trials(
    step: Callable, carry0: Any, trials: int, generations: int, seed: int, run_dir: Path, run_config: dict, chunk: int
) -> tuple[Any, dict]:
    """Iterate ``step(carries, keys (trials, …)) -> (carries, metrics)`` for ``generations`` generations.

    ``chunk`` generations run per host step (a ``lax.scan`` in one call); :mod:`mpjax.host.runloop`
    logs and checkpoints every chunk and resumes an interrupted run. Returns the final carries and
    per generation the metrics ``best_f``, ``mean_f`` (G, trials) and ``evaluations`` (G,) (the
    first trial's; all trials evaluate alike), plus the wall time; the curves are the metrics
    the run loop returns; ``generations_done`` tells how many generations they cover.

    Raises:
      RuntimeError: a resumed run whose metrics log lacks chunks its checkpoint covers.
    """
    out = _trials(step, carry0, trials, generations, seed, run_dir, run_config, chunk, partial=False)
    assert out is not None  # only a partial read finds nothing
    return out


def read_trials(
    step: Callable, carry0: Any, trials: int, generations: int, seed: int, run_dir: Path, run_config: dict, chunk: int
) -> tuple[Any, dict] | None:
    """What :func:`run_trials` returns, learning nothing: the generations finished so far, read from
    a copy of the run's latest checkpoint (a learner may hold the folder and be writing it);
    None when the run has no checkpoint yet."""
    return _trials(step, carry0, trials, generations, seed, run_dir, run_config, chunk, partial=True)


def _trials(step, carry0, trials, generations, seed, run_dir, run_config, chunk, partial: bool):
    chunk = max(1, min(chunk, generations))
    n_chunks = -(-generations // chunk)

    def chunk_step(carry, key):
        carry, metrics = jax.lax.scan(step, carry, jax.random.split(key, chunk * trials).reshape(chunk, trials, -1))
        return carry, {k: metrics[k] for k in ("best_f", "mean_f", "evaluations", "nonfinite")}

    options = runloop.RunOptions(
        run_dir=run_dir, iterations=n_chunks, checkpoint_every=5, resume=True, progress=False, cost_key=None
    )
    config = run_config | {"chunk": chunk}
    if partial:
        read = runloop.read_snapshot(jax.random.PRNGKey(seed + 1), chunk_step, carry0, options, config=config)
        if read is None:
            return None
        state, history = read[0].state, read[1]
        segments = _wall_segments(run_dir)
        n_chunks = len(history)
    else:
        t0 = time.perf_counter()
        result = runloop.run(jax.random.PRNGKey(seed + 1), jax.jit(chunk_step), carry0, options, config=config)
        segments = _add_wall_segment(run_dir, time.perf_counter() - t0)
        state, history = result.state, result.history
    if len(history) != n_chunks:  # a resumed run whose log lost lines its checkpoint covers
        raise RuntimeError(
            f"{run_dir}: the run loop returned metrics of {len(history)} chunks for {n_chunks}; "
            "its metrics.jsonl is incomplete: delete the run directory to start afresh"
        )

    def series(name):
        chunks = [np.asarray(r[name], float).reshape(chunk, trials) for r in history]
        return np.concatenate(chunks)[:generations]

    curve = {"best": series("best_f"), "mean": series("mean_f"), "evaluations": series("evaluations")[:, 0]}
    curve |= {"generations": generations, "generations_done": int(curve["best"].shape[0])}
    return state, curve | {"wall_s": sum(s["wall_s"] for s in segments), "wall_segments": segments}


def _wall_segments(run_dir: Path) -> list[dict]:
    path = Path(run_dir) / "wall.json"
    return json.loads(path.read_text())["segments"] if path.exists() else []


def _add_wall_segment(run_dir: Path, seconds: float) -> list[dict]:
    """Append this process's (device, seconds) to ``run_dir/wall.json``; the segments so far."""
    path = Path(run_dir) / "wall.json"
    segments = _wall_segments(run_dir)
    segments.append({"device": device()["kind"], "wall_s": round(seconds, 3)})  # as results.json names it
    path.write_text(json.dumps({"segments": segments}, indent=1))
    return segments


def learn(learner: Learner, trials: int, generations: int, seed: int, tag: str, chunk: int = 10) -> dict:
    """Run ``trials`` independent trials of ``generations`` generations; resumable.

    Returns:
      dict with ``episodes`` (G,) episodes per trial after each generation, ``best`` (G, trials)
      best-so-far cost, ``mean`` (G, trials) the generation's mean cost, ``best_x`` (trials, n),
      ``center`` (trials, n) the final search mean, ``wall_s``, ``generations`` and
      ``generations_done``.
    """
    out = _learn(learner, trials, generations, seed, tag, chunk, partial=False)
    assert out is not None  # only a partial read finds nothing
    return out


def read_learned(learner: Learner, trials: int, generations: int, seed: int, tag: str, chunk: int = 10) -> dict | None:
    """What :func:`learn` returns, learning nothing: the generations finished so far
    (:func:`read_trials`); None when the learner has not started."""
    return _learn(learner, trials, generations, seed, tag, chunk, partial=True)


def _learn(learner: Learner, trials: int, generations: int, seed: int, tag: str, chunk: int, partial: bool):
    method, config, params = learner.setup()
    keys = jax.random.split(jax.random.PRNGKey(seed), trials)
    carry0 = jax.vmap(lambda k: base.start(k, method, jnp.asarray(learner.mean), config, params))(keys)
    run_config = {
        "learner": learner.name,
        "trials": trials,
        "generations": generations,
        "seed": seed,
        "commit": commit(),
    }
    run_dir = RUNS / tag / learner.name / run_id()
    read = _trials(generation_fn(learner), carry0, trials, generations, seed, run_dir, run_config, chunk, partial)
    if read is None:
        return None
    carry, curve = read
    return {
        "episodes": curve["evaluations"] * learner.rollouts_per_sample,
        "best": curve["best"],
        "mean": curve["mean"],
        "best_x": np.asarray(carry.best_x),
        "center": np.asarray(method.center(carry.state)),
        "wall_s": curve["wall_s"],
        "wall_segments": curve["wall_segments"],
        "generations": generations,
        "generations_done": curve["generations_done"],
    }


def speedup(curves: dict, fast: str = "PMP-CMA", slow: str = "DMP-CMA") -> tuple[float, float, float, float]:
    """(threshold, episodes of ``fast``, episodes of ``slow``, their ratio) to a good cost: the
    threshold is 1.1 × the final mean cost of ``slow`` (a cost both reach); ratio NaN if ``fast`` never does."""
    threshold = 1.1 * float(np.mean(curves[slow]["best"][-1]))
    e_fast, e_slow = episodes_to_reach(curves[fast], threshold), episodes_to_reach(curves[slow], threshold)
    ratio = e_slow / e_fast if np.isfinite(e_fast) and e_fast > 0 else float("nan")
    return threshold, e_fast, e_slow, ratio


def episodes_to_reach(curve: dict, threshold: float) -> float:
    """Episodes after which the trials' mean best-so-far cost first is ≤ threshold (inf if never)."""
    mean_best = np.mean(curve["best"], axis=1)
    hit = np.nonzero(mean_best <= threshold)[0]
    return float(curve["episodes"][hit[0]]) if hit.size else float("inf")


def curve_figure(curves: dict[str, dict], title: str):
    """Learning curves against episodes, log–log: the mean over trials of the best-so-far cost and,
    shaded, the trials' interquartile range (a ± std band would cross zero on a log axis)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for name, c in curves.items():
        ax.plot(c["episodes"], c["best"].mean(axis=1), label=name)
        low, high = np.percentile(c["best"], [25, 75], axis=1)
        ax.fill_between(c["episodes"], low, high, alpha=0.2)
    ax.set(xscale="log", yscale="log", xlabel="episodes", ylabel="cost (best so far; mean, IQR)", title=title)
    ax.legend()
    return fig
