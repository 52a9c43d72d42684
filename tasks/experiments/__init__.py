"""Seed experiments as named, runnable configurations (the ``mpjax reproduce`` registry).

An experiment is ``run(args: ExperimentArgs) -> mpjax.host.report.Report``; the CLI times
it and writes the report. Later issues register their reproductions here.

Where an experiment keeps its run checkpoints and metrics (resumable runs): under
:func:`runs_root`, ``runs/reproduce`` unless the caller chose another folder with
:func:`runs_under` (``mpjax reproduce NAME --out DIR`` runs the experiment under ``DIR``, so a
reproduction writes nothing outside its ``--out``). Experiment modules name their folder as a
:class:`RunsPath`, which reads the root when a path is built from it, not when the module is
imported.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import time
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING

from mpjax._registry import Registry

if TYPE_CHECKING:
    from mpjax.host.report import Report


@dataclasses.dataclass(frozen=True)
class ExperimentArgs:
    quick: bool = False
    trials: int | None = None
    seed: int = 0
    partial: bool = False  # report from the learners' checkpoints, learn nothing (Experiment.partial)
    backend: str = "analytic"  # the tasks' physics: "analytic" or "mjx" (their MuJoCo MJX twins)


@dataclasses.dataclass(frozen=True)
class Experiment:
    name: str
    description: str
    run: Callable[[ExperimentArgs], Report]
    source: str  # where in the seeds the claims come from
    # ``mpjax reproduce NAME --partial`` is supported: a report of the learners finished so far
    # (read from their checkpoints, nothing learned), marked partial (Report.partial)
    partial: bool = False
    # the physics backends its tasks can run on (``mpjax reproduce NAME --backend mjx``: the
    # ``*-mjx`` twins of the analytic tasks, tasks/mjx_tasks.py)
    backends: tuple[str, ...] = ("analytic",)


EXPERIMENTS: Registry[Experiment] = Registry("experiment")

DEFAULT_RUNS = Path("runs") / "reproduce"
_runs_root = DEFAULT_RUNS


def runs_root() -> Path:
    """The folder under which experiments keep their run checkpoints (default ``runs/reproduce``)."""
    return _runs_root


@contextlib.contextmanager
def runs_under(folder: str | os.PathLike) -> Iterator[Path]:
    """Run the experiments of the block with their checkpoints under ``folder``."""
    global _runs_root
    previous, _runs_root = _runs_root, Path(folder)
    try:
        yield _runs_root
    finally:
        _runs_root = previous


class RunsPath:
    """``runs_root() / *parts``, resolved each time a path is built from it (``RUNS / tag``,
    ``RUNS.joinpath(...)``), so that :func:`runs_under` moves runs of modules imported earlier."""

    def __init__(self, *parts: str) -> None:
        self.parts = parts

    def __truediv__(self, other: str | os.PathLike) -> Path:
        return runs_root().joinpath(*self.parts, other)

    def joinpath(self, *others: str | os.PathLike) -> Path:
        return runs_root().joinpath(*self.parts, *others)

    def __fspath__(self) -> str:
        return str(runs_root().joinpath(*self.parts))

    def __repr__(self) -> str:
        return f"RunsPath({os.fspath(self)!r})"


def check_parts(
    parts: Iterable[str], known: Iterable[str], backend: str = "analytic", twins: Iterable[str] = ()
) -> tuple[str, ...]:
    """``parts`` as a tuple, each checked to be one of ``known`` and, on a ``backend`` other than
    ``"analytic"``, one of ``twins`` (the parts whose tasks have an MJX twin).

    Raises:
      ValueError: an unknown part, or a part without a twin on ``backend``.
    """
    parts, known, twins = tuple(parts), tuple(known), tuple(twins)
    for p in parts:
        if p not in known:
            raise ValueError(f"sub-experiment {p!r} is not known; allowed: {', '.join(known)}")
    no_twin = [p for p in parts if p not in twins] if backend != "analytic" else []
    if no_twin:
        raise ValueError(
            f"backend={backend!r}: part(s) {', '.join(no_twin)} have no MJX twin; parts with one: {', '.join(twins)}"
        )
    return parts


BACKENDS = ("analytic", "mjx")  # the physics a reproduction runs on (``mpjax reproduce NAME --backend``)


def twin_name(task: str, backend: str = "analytic") -> str:
    """The registry name of ``task`` on ``backend``: ``task`` itself on ``"analytic"``, its MJX
    twin ``task-mjx`` (:mod:`tasks.mjx_tasks`) on ``"mjx"``.

    Raises:
      ValueError: an unknown backend, or a task without a twin on it.
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend={backend!r} is not known; allowed: {', '.join(BACKENDS)}")
    if backend == "analytic":
        return task
    from tasks import registry  # (lazily: importing this package registers no tasks)

    name = f"{task}-{backend}"
    if name not in registry.names():
        raise ValueError(f"backend={backend!r}: task {task!r} has no such twin; allowed: analytic")
    return name


def on_backend(experiment: str, backend: str) -> str:
    """The report's name of ``experiment`` run on ``backend`` (``NAME``, or ``NAME-mjx``)."""
    return experiment if backend == "analytic" else f"{experiment}-{backend}"


def register(exp: Experiment) -> Experiment:
    return EXPERIMENTS.register(exp.name, exp)


def load_all() -> Registry[Experiment]:
    """Import every experiment module (each registers itself) and return the registry."""
    from tasks.experiments import (  # noqa: F401
        asg,
        balance_push,
        cgb_bandit,
        grasp_clutter,
        grasp_learning,
        lawer,
        mt_rl,
        pmp_balance4,
        pmp_via_point,
        synergies,
        vip,
    )

    return EXPERIMENTS


def learn_unless_held(label: str, learn: Callable[[], object], note: str = "") -> None:
    """Run one learner of a learner script (``scripts/*_learners.py``: one process per learner,
    several sharing one ``--out``) and print its wall time; one that another process holds
    (:class:`mpjax.host.runloop.RunDirLocked`) is skipped with a line, so the script goes on."""
    from mpjax.host import runloop  # heavy; only the learner scripts need it

    t0 = time.perf_counter()
    try:
        learn()
    except runloop.RunDirLocked as e:
        print(f"{label}: skipped, {e}", flush=True)
        return
    print(f"{label}: {time.perf_counter() - t0:.0f} s{note}", flush=True)
