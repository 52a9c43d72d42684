"""The rollout study behind ``mpjax demo``: every registered task under built-in policies.

For each task it compiles **one** program — B episodes in one call with the whole
trajectory recorded (:func:`compile_full_rollout`) — and runs it once per policy. Both built-in policies go through that
one program: the zero policy is the uniform-random policy with the degenerate box
[0, 0] (``U[0, 0]`` draws exactly 0), so a task costs one compilation however many
policies the study shows. Compile time is measured apart from run time (ahead-of-time
``lower().compile()``), so each policy's episodes run exactly once, and a compiled program
is kept for the process: studying a task again (or the task tests, which check every
task's trajectory through this program) compiles nothing new.

What a task's panel of the figure shows depends on the task's shape, and the panel title
says which:

* ``trajectory`` -- the task has an observation and more than one step: the first
  observation coordinate over time for a few random-policy episodes, each drawn up to the
  step at which it ended.
* ``outcome`` -- a one-step task, or one without observations (a bandit, a single
  decision, a discrete success/failure): the episode return against the first action
  coordinate, one dot per random-policy episode.
* ``returns`` -- neither an observation nor an action to plot against: a histogram of the
  random-policy returns.

Host-side: it times, and it draws the figure; the library cores it calls stay pure.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from mpjax import policies
from mpjax import rollout as ro
from mpjax.types import Task

STUDY_POLICIES = ("zero", "random")
PANEL_KINDS = ("trajectory", "outcome", "returns")


@dataclasses.dataclass(frozen=True)
class TaskPanel:
    """What the figure shows of one task (random-policy episodes).

    Attributes:
      kind: one of :data:`PANEL_KINDS` (see the module docstring).
      times: (T,) control times in seconds.
      observations: (n, T, O) of ``n`` plotted episodes (``trajectory`` panels).
      valid: (n, T) whether step t was still part of the episode.
      first_actions: (B,) first action coordinate at the first step (``outcome`` panels).
      returns: (B,) episode returns (``-inf`` for a non-finite episode).
    """

    kind: str
    times: np.ndarray
    observations: np.ndarray
    valid: np.ndarray
    first_actions: np.ndarray
    returns: np.ndarray


def panel_kind(task: Task) -> str:
    """Which panel :func:`plot_study` draws for ``task`` (see the module docstring)."""
    spec = task.spec
    if spec.obs_dim > 0 and spec.horizon > 1:
        return "trajectory"
    if spec.action_dim > 0:
        return "outcome"
    return "returns"


def study_policy(name: str, task: Task) -> tuple[Any, tuple[jax.Array, jax.Array]]:
    """``(policy, params)`` of built-in policy ``name`` as the study runs it.

    Every study policy is :func:`mpjax.policies.uniform_random` with its own box, so that
    one compiled rollout serves them all: ``"random"`` uses the task's action box,
    ``"zero"`` the box [0, 0].
    """
    if name not in STUDY_POLICIES:
        raise ValueError(f"policy_names contains {name!r}; allowed: {', '.join(STUDY_POLICIES)}")
    low, high = policies.uniform_params(task)
    if name == "zero":
        low, high = jnp.zeros_like(low), jnp.zeros_like(high)
    return policies.uniform_random, (low, high)


# Compiled programs of this process, keyed by the arguments' structure and shapes, so that a
# task is compiled once however often it is studied (the demo and the task tests share them).
_COMPILED: dict[Any, tuple[Any, float]] = {}


def _signature(tree: Any) -> Any:
    leaves, treedef = jax.tree.flatten(tree)
    return treedef, tuple((np.shape(x), jnp.result_type(x), getattr(x, "weak_type", False)) for x in leaves)


def compile_full_rollout(keys: jax.Array, task: Task, params: Any) -> tuple[Any, float]:
    """The program ``(keys, task, params) -> rollout_batch(keys, task, uniform_random, params,
    record="full")``, compiled ahead of time once per argument structure and shape in this
    process.

    Args:
      keys: (B,) episode keys.
      task: the task (an argument of the program, not a constant).
      params: ``(low (A,), high (A,))`` of :func:`mpjax.policies.uniform_random`.

    Returns:
      ``(compiled, compile_s)``: call ``compiled(keys, task, params)`` for the
      :class:`~mpjax.types.Trajectory` (leading axis B, time-indexed fields (B, T, ...));
      ``compile_s`` is the time its compilation took when it was first compiled.
    """

    def run(keys_, task_, params_):
        return ro.rollout_batch(keys_, task_, policies.uniform_random, params_, record="full", mesh=None)

    signature = _signature((keys, task, params))
    if signature not in _COMPILED:
        t0 = time.perf_counter()
        compiled = jax.jit(run).lower(keys, task, params).compile()
        _COMPILED[signature] = (compiled, time.perf_counter() - t0)
    return _COMPILED[signature]


def rollout_study(
    tasks: Mapping[str, Task],
    episodes: int = 1024,
    seed: int = 0,
    policy_names: Sequence[str] = STUDY_POLICIES,
    n_plot: int = 8,
) -> tuple[list[dict[str, Any]], dict[str, TaskPanel]]:
    """Roll out every task under every policy; one compilation per task.

    Args:
      tasks: name -> task (e.g. ``{n: registry.make(n) for n in registry.names()}``).
      episodes: B, episodes per task and policy (one call).
      seed: the study's PRNG seed; task i's episodes use ``fold_in(PRNGKey(seed), i)``.
      policy_names: a non-empty subset of :data:`STUDY_POLICIES`; the last one is plotted.
      n_plot: how many episodes a ``trajectory`` panel draws.

    Returns:
      ``(rows, panels)``: one row of statistics per (task, policy) — the keys of
      :func:`mpjax.rollout.summarize` plus ``task``, ``policy``, ``backend``,
      ``compile_s`` (this task's one compilation, shared by its policies), ``run_s``,
      ``steps_per_s``, ``dt``, ``horizon``, ``panel`` — and one :class:`TaskPanel` per task.
    """
    if not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes={episodes!r} must be an integer >= 1")
    if not isinstance(n_plot, int) or n_plot < 1:
        raise ValueError(f"n_plot={n_plot!r} must be an integer >= 1")
    policy_names = tuple(policy_names)
    if not policy_names:
        raise ValueError("policy_names is empty; give at least one of " + ", ".join(STUDY_POLICIES))
    unknown = [p for p in policy_names if p not in STUDY_POLICIES]
    if unknown:
        raise ValueError(f"policy_names={policy_names!r} has {unknown}; allowed: {', '.join(STUDY_POLICIES)}")
    rows: list[dict[str, Any]] = []
    panels: dict[str, TaskPanel] = {}
    root = jax.random.PRNGKey(seed)
    for index, (name, task) in enumerate(tasks.items()):
        spec = task.spec
        keys = ro.episode_keys(jax.random.fold_in(root, index), episodes)
        for pol_name in policy_names:
            _, params = study_policy(pol_name, task)
            compiled, compile_s = compile_full_rollout(keys, task, params)
            t0 = time.perf_counter()
            traj = jax.block_until_ready(compiled(keys, task, params))
            run_s = time.perf_counter() - t0
            kind = panel_kind(task)
            rows.append(
                {
                    "task": name,
                    "policy": pol_name,
                    "backend": spec.backend,
                    **{k: float(v) for k, v in ro.summarize(traj).items()},
                    "compile_s": compile_s,
                    "run_s": run_s,
                    "steps_per_s": episodes * spec.horizon / run_s,
                    "dt": spec.dt,
                    "horizon": spec.horizon,
                    "panel": kind,
                }
            )
            if pol_name == policy_names[-1]:
                panels[name] = _panel(kind, spec.dt, traj, n_plot)
    return rows, panels


def _panel(kind: str, dt: float, traj, n_plot: int) -> TaskPanel:
    dones = np.asarray(traj.dones)  # (B, T): done after step t
    horizon = dones.shape[1]
    # step t belongs to the episode when the episode was not done before it
    valid = ~np.concatenate([np.zeros((dones.shape[0], 1), bool), dones[:, :-1]], axis=1)
    actions = np.asarray(traj.actions)
    return TaskPanel(
        kind=kind,
        times=np.arange(horizon) * dt,
        observations=np.asarray(traj.observations)[:n_plot],
        valid=valid[:n_plot],
        first_actions=actions[:, 0, 0] if actions.shape[-1] else np.zeros(actions.shape[0]),
        returns=np.asarray(traj.episode_return),
    )


def plot_study(panels: Mapping[str, TaskPanel], path: str | Path, policy: str = "random") -> Path:
    """A grid with one panel per task; each title says what it shows. Returns the PNG path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not panels:
        raise ValueError("panels is empty: nothing to plot")
    n = len(panels)
    cols = min(4, n)
    n_rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(n_rows, cols, figsize=(4 * cols, 2.9 * n_rows), squeeze=False)
    for ax, (name, panel) in zip(axes.ravel(), panels.items(), strict=False):
        if panel.kind == "trajectory":
            values = panel.observations[..., 0]
            span = float(np.ptp(values[panel.valid])) if panel.valid.any() else 0.0
            for obs, valid in zip(values, panel.valid, strict=True):
                t, y = panel.times[valid], obs[valid].astype(float)
                # break the line where it jumps by more than half the panel's range in one
                # step (a wrapped angle going from π to −π), instead of drawing a vertical
                y[1:][np.abs(np.diff(y)) > 0.5 * span] = np.nan
                ax.plot(t, y, lw=0.8)
            ax.set_xlabel("t (s)", fontsize=8)
            ax.set_ylabel("obs[0]", fontsize=8)
            what = f"obs[0] over time, {panel.observations.shape[0]} episodes"
        elif panel.kind == "outcome":
            finite = np.isfinite(panel.returns)
            ax.scatter(panel.first_actions[finite], panel.returns[finite], s=4, alpha=0.5, lw=0)
            ax.set_xlabel("action[0]", fontsize=8)
            ax.set_ylabel("return", fontsize=8)
            what = f"return vs action, {int(finite.sum())} episodes"
        elif panel.kind == "returns":
            finite = np.isfinite(panel.returns)
            ax.hist(panel.returns[finite], bins=30)
            ax.set_xlabel("return", fontsize=8)
            ax.set_ylabel("episodes", fontsize=8)
            what = f"histogram of {int(finite.sum())} returns"
        else:
            raise ValueError(f"panel {name!r} has kind {panel.kind!r}; allowed: {', '.join(PANEL_KINDS)}")
        ax.set_title(f"{name}\n{what} ({policy} policy)", fontsize=8)
        ax.tick_params(labelsize=7)
    for ax in axes.ravel()[n:]:
        ax.axis("off")
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def format_sig(value: float, digits: int = 3) -> str:
    """``value`` to ``digits`` significant digits, compactly: ``-1.04e5``, ``0.921``, ``31``."""
    if not np.isfinite(value):
        return "nan" if np.isnan(value) else ("inf" if value > 0 else "-inf")
    text = f"{value:.{digits}g}"
    if "e" in text:
        mantissa, exponent = text.split("e")
        text = f"{mantissa}e{int(exponent)}"
    return text


# (header, row -> text) of the table; CONSOLE_COLUMNS is the subset printed to a terminal
TABLE_COLUMNS: dict[str, Any] = {
    "task": lambda r: r["task"],
    "policy": lambda r: r["policy"],
    "episodes": lambda r: str(int(r["episodes"])),
    "return": lambda r: format_sig(r["return_mean"]),
    "± std": lambda r: format_sig(r["return_std"]),
    "ended": lambda r: f"{100 * r['terminated_rate']:.0f}%",
    "length": lambda r: f"{format_sig(r['length_mean'])}/{r['horizon']}",
    "non-finite": lambda r: str(int(r["nonfinite_count"])),
    "Msteps/s": lambda r: format_sig(r["steps_per_s"] / 1e6),
    "compile s": lambda r: format_sig(r["compile_s"]),
    "run s": lambda r: format_sig(r["run_s"]),
}
CONSOLE_COLUMNS = ("task", "policy", "return", "± std", "ended", "Msteps/s", "compile s")


def table_cells(rows: Sequence[Mapping[str, Any]], columns: Sequence[str]) -> list[list[str]]:
    """The formatted cells of ``rows`` under ``columns`` (names of :data:`TABLE_COLUMNS`)."""
    unknown = [c for c in columns if c not in TABLE_COLUMNS]
    if unknown:
        raise ValueError(f"columns {unknown} are not known; allowed: {', '.join(TABLE_COLUMNS)}")
    return [[TABLE_COLUMNS[c](r) for c in columns] for r in rows]


def markdown_table(rows: Sequence[Mapping[str, Any]], columns: Sequence[str] = tuple(TABLE_COLUMNS)) -> str:
    """The study as a markdown table (all columns by default)."""
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(cells) + " |" for cells in table_cells(rows, columns)]
    return "\n".join(lines)
