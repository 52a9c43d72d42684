"""Host-side training of a search problem: trials × generations through the run loop.

A :class:`Problem` is what a movement representation on a task gives a search method: the
search dimension n, the initial mean, the box, and ``evaluate(key, X (λ, n))`` in the form
:func:`mpjax.search.base.generation` takes it (costs (λ,) for the fitness methods, a
:class:`~mpjax.search.step_based.StepRollouts` record for the step-based ones). This module
turns it into the one compiled call per run-loop iteration that the reproductions use:

  iteration = ``chunk`` generations (a ``lax.scan``) of ``jax.vmap(generation)`` over the
  ``trials`` independent searches (their carries stacked on a leading (trials,) axis),

iterated by :func:`mpjax.host.runloop.run` (progress bar with the live best and mean cost,
``metrics.jsonl``, TensorBoard, optional Weights & Biases, orbax checkpoints of the carries,
the key and the iteration, bit-identical resume, eval-only). Nothing here knows a task:
the task-specific builders live in ``tasks/experiments/train.py`` (``mpjax train``).

Notation: G generations per trial, C = ``chunk`` generations per iteration, R trials,
λ the population size, E evaluation episodes.

Metrics of one iteration (one JSONL line):

* ``best_f``, ``mean_f``: (C·R,) per generation and trial, row-major (generation, trial): the
  best-so-far cost and the generation's mean cost (:func:`mpjax.search.base.generation`);
* ``episodes``: (C,) episodes one trial has used after each generation (evaluations times
  the rollouts behind one evaluation);
* ``cost``: () the best cost of any trial so far; ``cost_mean``: () the trials' mean of the
  last generation's mean cost (what the progress bar shows); ``env_steps``: () environment
  steps of the iteration (steps/s).

Evaluation (at the end, and ``eval_only``): each trial's best sample and its search centre
(clipped into the box) rolled out on E episodes by ``Problem.make_fitness(E)``: ``best_cost``
and ``center_cost`` (R,) mean costs, with their minimum and mean.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from mpjax.host import runloop
from mpjax.search import base
from mpjax.types import Key, Metrics, PyTree, Trajectory


@dataclasses.dataclass(frozen=True)
class Problem:
    """A search problem: a representation's parameter vector on a task.

    Attributes:
      name: label (``"dmp on via-point"``).
      n: search dimension.
      mean: (n,) initial mean.
      evaluate: ``evaluate(key, X (λ, n))`` for :func:`mpjax.search.base.generation`: costs
        (λ,) (``evaluation`` FITNESS) or a step-based record (ROLLOUTS).
      evaluation: which of the two ``evaluate`` returns.
      bounds: the search box (or None).
      make_fitness: ``make_fitness(episodes) -> fitness(key, X (λ, n)) -> (λ,)`` the mean
        cost over ``episodes`` rollouts of each row, exploration-free (evaluation).
      rollouts_per_sample: episodes behind one evaluation of ``evaluate``.
      horizon: steps per episode (steps/s).
      make_rollout: ``make_rollout(episodes) -> rollout(key, x (n,)) -> Trajectory`` with a
        leading (episodes,) axis and ``record="full"``: the episodes whose mean cost is
        ``make_fitness(episodes)(key, x[None])`` (the same keys and policy), what ``mpjax
        render`` shows of a run; None where the representation has no such rollout.
    """

    name: str
    n: int
    mean: np.ndarray
    evaluate: Callable[[Key, jax.Array], Any]
    evaluation: base.Evaluation
    bounds: base.Bounds | None
    make_fitness: Callable[[int], Callable[[Key, jax.Array], jax.Array]]
    rollouts_per_sample: int = 1
    horizon: int = 1
    make_rollout: Callable[[int], Callable[[Key, jax.Array], Trajectory]] | None = None


@dataclasses.dataclass(frozen=True)
class Learner:
    """A search method set up for a :class:`Problem`: ``(method, config, params)``."""

    method: base.Method
    config: Any
    params: PyTree


def make_learner(
    problem: Problem,
    method: str,
    *,
    popsize: int | None = None,
    method_config: Mapping[str, Any] | None = None,
    method_params: Mapping[str, Any] | None = None,
) -> Learner:
    """The registered ``method`` with its Config (n, popsize, further fields) and Params.

    Raises:
      ValueError: an unknown method; a method whose evaluation kind the problem does not
        provide (a fitness method on a step-based record or the reverse); unknown Config
        or Params fields.
    """
    m = base.METHODS.get(method)
    if m.evaluation is not problem.evaluation:
        raise ValueError(
            f"method={method!r} learns from {m.evaluation.value}, but {problem.name} provides "
            f"{problem.evaluation.value}"
        )
    extra = dict(method_config or {})
    fields = {f.name for f in dataclasses.fields(m.config)}  # type: ignore[arg-type]  # Configs are dataclasses
    unknown = sorted(set(extra) - fields)
    if unknown:
        raise ValueError(f"method_config has {unknown}; {method}.Config fields: {', '.join(sorted(fields))}")
    config = m.config(n=problem.n, popsize=popsize, **extra)
    params = m.default_params(config)
    if method_params:
        params = base.params_with(params, **dict(method_params))
    return Learner(m, config, params)


def init_carries(key: Key, problem: Problem, learner: Learner, trials: int) -> base.SearchCarry:
    """The (trials,)-stacked :class:`~mpjax.search.base.SearchCarry` before the first generation."""
    mean = jnp.asarray(problem.mean)
    keys = jax.random.split(key, trials)
    return jax.vmap(lambda k: base.start(k, learner.method, mean, learner.config, learner.params))(keys)


def make_step(
    problem: Problem, learner: Learner, trials: int, chunk: int
) -> Callable[[PyTree, Key], tuple[PyTree, Metrics]]:
    """``step(carries, key) -> (carries, metrics)``: ``chunk`` generations of every trial, jitted
    (one compiled call; the module docstring lists the metrics)."""
    method, config, params = learner.method, learner.config, learner.params

    def one(carry, key):
        return base.generation(key, method, problem.evaluate, config, params, carry, bounds=problem.bounds)

    generation = jax.vmap(one)
    per_gen = learner.config.popsize * problem.rollouts_per_sample * problem.horizon * trials

    def step(carries, key):
        keys = jax.random.split(key, chunk * trials).reshape(chunk, trials, -1)
        carries, metrics = jax.lax.scan(generation, carries, keys)
        best, mean = metrics["best_f"], metrics["mean_f"]  # (C, R)
        finite_best = jnp.where(jnp.isfinite(best[-1]), best[-1], jnp.inf)
        out = {
            "best_f": best.reshape(-1),
            "mean_f": mean.reshape(-1),
            "episodes": metrics["evaluations"][:, 0] * problem.rollouts_per_sample,
            "cost": jnp.min(finite_best),
            "cost_mean": jnp.mean(mean[-1]),
            "env_steps": jnp.asarray(chunk * per_gen, jnp.float32),
        }
        return carries, out

    return jax.jit(step)


def make_eval(problem: Problem, learner: Learner, episodes: int) -> Callable[[PyTree, Key], Metrics]:
    """``eval(carries, key) -> metrics``: every trial's best sample and clipped centre rolled
    out on ``episodes`` episodes (module docstring), jitted."""
    fitness = problem.make_fitness(episodes)
    center = jax.vmap(learner.method.center)

    def evaluate(carries, key):
        x_center = center(carries.state)
        if problem.bounds is not None:
            low = problem.bounds.low.astype(x_center.dtype)[None]
            high = problem.bounds.high.astype(x_center.dtype)[None]
            x_center = jnp.clip(x_center, low, high)
        rows = jnp.concatenate([carries.best_x, x_center.astype(carries.best_x.dtype)])
        costs = fitness(key, rows)
        trials = carries.best_x.shape[0]
        best, cen = costs[:trials], costs[trials:]
        return {
            "best_cost": best,
            "center_cost": cen,
            "best_cost_min": jnp.min(best),
            "best_cost_mean": jnp.mean(best),
            "center_cost_mean": jnp.mean(cen),
            "episodes": jnp.asarray(episodes, jnp.int32),
        }

    return jax.jit(evaluate)


@dataclasses.dataclass
class Compiled:
    """The jitted programs of one training set-up (kept per process: a second run, a resume or
    an eval-only run of the same set-up compiles nothing new)."""

    problem: Problem
    learner: Learner
    step: Callable
    evaluate: Callable
    carries0: PyTree


def train(
    compiled: Compiled,
    seed: int,
    options: runloop.RunOptions,
    config: dict,
) -> runloop.RunResult:
    """Run (or resume, or only evaluate) a training set-up through :func:`mpjax.host.runloop.run`.

    ``options.iterations`` counts iterations of ``chunk`` generations; ``config`` is stored
    with every checkpoint (a resumed run must have the same one).
    """
    options = dataclasses.replace(options, cost_key="cost", mean_key="cost_mean", steps_key="env_steps")
    return runloop.run(
        jax.random.fold_in(jax.random.PRNGKey(seed), 1),  # PRNGKey(seed) itself made the initial carries
        compiled.step,
        compiled.carries0,
        options,
        config=config,
        eval_fn=compiled.evaluate,
    )


def curves(history: list[runloop.LogRecord], trials: int) -> dict[str, np.ndarray]:
    """``{"episodes" (G,), "best" (G, R), "mean" (G, R)}`` from a run's metrics records."""
    if not history:
        return {"episodes": np.zeros(0), "best": np.zeros((0, trials)), "mean": np.zeros((0, trials))}
    best = np.concatenate([np.asarray(r["best_f"], float).reshape(-1, trials) for r in history])
    mean = np.concatenate([np.asarray(r["mean_f"], float).reshape(-1, trials) for r in history])
    episodes = np.concatenate([np.asarray(r["episodes"], float).reshape(-1) for r in history])
    return {"episodes": episodes, "best": best, "mean": mean}


def plot_curve(history: list[runloop.LogRecord], trials: int, path: str | Path, title: str) -> Path:
    """The learning curve: the trials' mean best-so-far cost against episodes (their range
    shaded) and the mean of the generations' mean costs (dashed). Log cost axis when all
    plotted costs are positive. Returns the PNG path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    c = curves(history, trials)
    fig, ax = plt.subplots(figsize=(6, 4))
    episodes = c["episodes"]
    best = np.where(np.isfinite(c["best"]), c["best"], np.nan)
    mean = np.where(np.isfinite(c["mean"]), c["mean"], np.nan)
    if episodes.size:
        ax.plot(episodes, np.nanmean(best, axis=1), label=f"best so far (mean of {trials} trials)")
        if trials > 1:
            ax.fill_between(
                episodes, np.nanmin(best, axis=1), np.nanmax(best, axis=1), alpha=0.2, label="trials' range"
            )
        ax.plot(episodes, np.nanmean(mean, axis=1), "--", label="generation mean")
        values = np.concatenate([best.ravel(), mean.ravel()])
        values = values[np.isfinite(values)]
        if values.size and values.min() > 0:
            ax.set_yscale("log")
    ax.set(xlabel="episodes per trial", ylabel="cost (lower is better)", title=title)
    ax.legend(fontsize=8)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


__all__ = [
    "Compiled",
    "Learner",
    "Problem",
    "curves",
    "init_carries",
    "make_eval",
    "make_learner",
    "make_step",
    "plot_curve",
    "train",
]
