"""Host-side run loop for learners: progress bar, JSONL metrics, checkpoints, resume.

The library cores are pure ``step(state, key) -> (state, metrics)`` functions; this module
is the one place that iterates them on the host:

* a rich progress bar (iteration, best and mean cost, env steps/s);
* ``metrics.jsonl`` in the run directory, one line per iteration; optionally TensorBoard event
  files (``tensorboard/``, tensorboardX; a resumed run purges the events after its checkpoint)
  and a Weights & Biases run (off by default; ``wandb`` is imported only when enabled);
* periodic checkpoints of the full learner state, the PRNG key, the iteration and the run
  config with orbax-checkpoint. Orbax writes each checkpoint to a temporary directory and
  renames it when complete, so a kill mid-write never corrupts the last good checkpoint;
* ``resume=True`` continues from the latest checkpoint **bit-identically** on the same
  device (the state, key and iteration are restored exactly, and the metrics log is cut
  back to the checkpoint); the returned history still holds every iteration's metrics
  (those before the checkpoint read back from the log);
* ``eval_only=True`` loads the latest checkpoint and only evaluates it.

Example::

    options = RunOptions(run_dir="runs/cma", iterations=200, checkpoint_every=20)
    result = run(key, jax.jit(learner_step), init_state, options, config={"sigma0": 0.3})
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from mpjax.host import jsonio
from mpjax.types import Key, Metrics, PyTree

StepFn = Callable[[PyTree, Key], tuple[PyTree, Metrics]]
EvalFn = Callable[[PyTree, Key], Metrics]
# One line of metrics.jsonl as Python floats: a scalar metric is a float, a vector one a list
LogRecord = dict[str, float | list[float]]


@dataclasses.dataclass
class RunOptions:
    """How to run a learner.

    Attributes:
      run_dir: directory for ``metrics.jsonl``, ``checkpoints/``, ``config.json``,
        ``eval.json`` (created).
      iterations: total number of iterations of the run (a resumed run continues to it).
      checkpoint_every: save every this many iterations (and at the end); 0 disables.
      keep: number of checkpoints kept.
      resume: continue from the latest checkpoint in ``run_dir``.
      eval_only: load the latest checkpoint and only evaluate.
      progress: show a progress bar.
      cost_key: metric shown as "best" (minimum so far) on the progress bar, if present.
      mean_key: metric shown as "mean" (its latest value) on the progress bar, if present.
      steps_key: metric counting environment steps per iteration, for steps/s.
      tensorboard: also write every record's metrics as TensorBoard scalars under
        ``run_dir/tensorboard`` (a vector metric as its ``/mean`` and ``/min``).
      wandb: ``None`` (off) or the keyword arguments of ``wandb.init`` (``project``, ...): log
        every record to Weights & Biases. Needs the ``wandb`` package.
    """

    run_dir: str | os.PathLike
    iterations: int
    checkpoint_every: int = 10
    keep: int = 3
    resume: bool = False
    eval_only: bool = False
    progress: bool = True
    cost_key: str | None = "cost"
    mean_key: str | None = None
    steps_key: str | None = "env_steps"
    tensorboard: bool = False
    wandb: dict | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.iterations, int) or self.iterations < 0:
            raise ValueError(f"iterations={self.iterations!r} must be an integer >= 0")
        if not isinstance(self.checkpoint_every, int) or self.checkpoint_every < 0:
            raise ValueError(f"checkpoint_every={self.checkpoint_every!r} must be an integer >= 0")
        if not isinstance(self.keep, int) or self.keep < 1:
            raise ValueError(f"keep={self.keep!r} must be an integer >= 1")


@dataclasses.dataclass
class RunResult:
    """What :func:`run` returns: the final state and key, the iteration reached, the metrics
    of iterations 0 … iteration − 1 (a resumed run's earlier ones from its log; none with
    ``eval_only``), and the evaluation metrics (if any)."""

    state: PyTree
    key: Key
    iteration: int
    history: list[LogRecord]
    eval_metrics: LogRecord | None


def add_run_arguments(parser: argparse.ArgumentParser, *, iterations: int = 100) -> None:
    """Add ``--run-dir --iterations --checkpoint-every --resume --eval-only --no-progress``."""
    parser.add_argument("--run-dir", default=None, help="run directory (default: runs/<name>)")
    parser.add_argument("--iterations", type=int, default=iterations, help="total iterations")
    parser.add_argument("--checkpoint-every", type=int, default=10, help="checkpoint period (0: off)")
    parser.add_argument("--resume", action="store_true", help="continue from the latest checkpoint")
    parser.add_argument("--eval-only", action="store_true", help="evaluate the latest checkpoint only")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def options_from_args(args: argparse.Namespace, default_run_dir: str) -> RunOptions:
    return RunOptions(
        run_dir=args.run_dir or default_run_dir,
        iterations=args.iterations,
        checkpoint_every=args.checkpoint_every,
        resume=args.resume,
        eval_only=args.eval_only,
        progress=not args.no_progress,
    )


# ---------------------------------------------------------------------------------------
# Checkpoints


def _raw_key(key: Key) -> jax.Array:
    return jax.random.key_data(key) if jnp.issubdtype(key.dtype, jax.dtypes.prng_key) else key


def _restore_key(raw: Any, like: Key) -> Key:
    raw = jnp.asarray(raw)
    if jnp.issubdtype(like.dtype, jax.dtypes.prng_key):
        return jax.random.wrap_key_data(raw, impl=jax.random.key_impl(like))
    return raw.astype(like.dtype)


def _to_host(tree: PyTree) -> PyTree:
    return jax.tree.map(np.asarray, jax.device_get(tree))


class Checkpointer:
    """Orbax checkpoints of ``{state, key, iteration}`` plus the run config (JSON)."""

    def __init__(self, directory: str | os.PathLike, keep: int = 3):
        import orbax.checkpoint as ocp  # heavy import; only runs that checkpoint pay it

        self._ocp = ocp
        self.directory = Path(directory).absolute()
        self.manager = ocp.CheckpointManager(
            self.directory,
            options=ocp.CheckpointManagerOptions(
                max_to_keep=keep,
                create=True,
                enable_async_checkpointing=False,
                cleanup_tmp_directories=True,
            ),
        )

    def latest(self) -> int | None:
        return self.manager.latest_step()

    def save(self, iteration: int, state: PyTree, key: Key, config: dict) -> None:
        ocp = self._ocp
        payload = {
            "state": _to_host(state),
            "key": np.asarray(_raw_key(key)),
            "iteration": np.asarray(iteration, np.int64),
        }
        self.manager.save(
            iteration,
            args=ocp.args.Composite(payload=ocp.args.StandardSave(payload), config=ocp.args.JsonSave(config)),
        )
        self.manager.wait_until_finished()

    def restore(self, state_like: PyTree, key_like: Key, iteration: int | None = None) -> tuple[PyTree, Key, int, Any]:
        """Returns ``(state, key, iteration, config)`` of a checkpoint (latest by default)."""
        ocp = self._ocp
        step = self.latest() if iteration is None else iteration
        if step is None:
            raise FileNotFoundError(f"no checkpoint in {self.directory}")
        abstract = {
            "state": _to_host(state_like),
            "key": np.asarray(_raw_key(key_like)),
            "iteration": np.asarray(0, np.int64),
        }
        restored = self.manager.restore(
            step,
            args=ocp.args.Composite(payload=ocp.args.StandardRestore(abstract), config=ocp.args.JsonRestore()),
        )
        payload = restored["payload"]
        state = jax.tree.map(
            lambda like, value: jnp.asarray(value, dtype=jnp.asarray(like).dtype), state_like, payload["state"]
        )
        return state, _restore_key(payload["key"], key_like), int(payload["iteration"]), restored["config"]

    def restore_raw(self, iteration: int | None = None) -> tuple[dict, Any]:
        """``(payload, config)`` of a checkpoint (latest by default) read without a template:
        ``payload`` is ``{"state", "key", "iteration"}`` with the state as saved, nested dicts of
        NumPy arrays (a dataclass state by its field names), for readers that do not rebuild the
        learner (``mpjax render``)."""
        ocp = self._ocp
        step = self.latest() if iteration is None else iteration
        if step is None:
            raise FileNotFoundError(f"no checkpoint in {self.directory}")
        restored = self.manager.restore(
            step, args=ocp.args.Composite(payload=ocp.args.StandardRestore(), config=ocp.args.JsonRestore())
        )
        return restored["payload"], restored["config"]

    def close(self) -> None:
        self.manager.close()


# ---------------------------------------------------------------------------------------
# Metrics log


def _floats(metrics: Metrics) -> LogRecord:
    out: LogRecord = {}
    for name, value in jax.device_get(metrics).items():
        arr = np.asarray(value)
        out[name] = float(arr.reshape(())) if arr.ndim == 0 else [float(v) for v in arr.ravel()]
    return out


def _truncate_log(path: Path, iteration: int) -> list[LogRecord]:
    """Keep only the log lines of iterations < ``iteration`` (those the checkpoint covers);
    returns their records as :func:`run` records them (non-finite values back to floats)."""
    if not path.exists():
        return []
    kept = [line for line in path.read_text().splitlines() if line and json.loads(line)["iteration"] < iteration]
    tmp = path.with_suffix(".tmp")
    tmp.write_text("".join(line + "\n" for line in kept))
    tmp.replace(path)
    return [{k: _from_json(v) for k, v in json.loads(line).items()} for line in kept]


def _from_json(value: Any) -> Any:
    """Undo :mod:`mpjax.host.jsonio`'s strings for non-finite floats ("inf", "-inf", "nan")."""
    if isinstance(value, list):
        return [_from_json(v) for v in value]
    return float(value) if value in ("inf", "-inf", "nan") else value


# ---------------------------------------------------------------------------------------
# The loop


def run(
    key: Key,
    step_fn: StepFn,
    init_state: PyTree,
    options: RunOptions,
    *,
    config: dict | None = None,
    eval_fn: EvalFn | None = None,
) -> RunResult:
    """Iterate ``state, metrics = step_fn(state, subkey)`` with logging and checkpoints.

    Args:
      key: the run's PRNG key; iteration i uses the i-th split of it.
      step_fn: one learner iteration, ideally jitted: ``(state, key) -> (state, metrics)``.
      init_state: the learner state at iteration 0 (also the template for restoring).
      options: :class:`RunOptions`.
      config: JSON-serialisable run configuration, stored with every checkpoint; a resumed
        run must have the same config.
      eval_fn: ``(state, key) -> metrics`` evaluated at the end (and in ``eval_only``).

    Returns:
      :class:`RunResult`.

    Raises:
      ValueError: resuming with a different config.
      FileNotFoundError: ``eval_only`` without a checkpoint.
    """
    config = dict(config or {})
    run_dir = Path(options.run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    log_path = run_dir / "metrics.jsonl"
    ckpt = Checkpointer(run_dir / "checkpoints", keep=options.keep)
    state, iteration = init_state, 0
    try:
        if options.resume or options.eval_only:
            if ckpt.latest() is None:
                if options.eval_only:
                    raise FileNotFoundError(f"--eval-only: no checkpoint in {ckpt.directory}")
            else:
                state, key, iteration, stored = ckpt.restore(init_state, key)
                if stored != json.loads(json.dumps(config)):
                    raise ValueError(f"cannot resume {run_dir}: its config {stored} differs from this run's {config}")
        if options.eval_only:
            eval_metrics = _evaluate(eval_fn, state, key, run_dir, iteration)
            return RunResult(state, key, iteration, [], eval_metrics)
        if not options.resume:
            log_path.unlink(missing_ok=True)
        history = _truncate_log(log_path, iteration)
        (run_dir / "config.json").write_text(json.dumps(config, indent=2, sort_keys=True))

        writers = _open_writers(options, run_dir, iteration, config)
        with _Progress(options, start=iteration) as bar, log_path.open("a") as log, writers:
            while iteration < options.iterations:
                key, sub = jax.random.split(key)
                state, metrics = step_fn(state, sub)
                record = {"iteration": iteration, **_floats(metrics)}
                log.write(jsonio.dumps(record) + "\n")
                log.flush()
                writers.write(record)
                history.append(record)
                iteration += 1
                bar.update(record)
                every = options.checkpoint_every
                if every and (iteration % every == 0 or iteration == options.iterations):
                    ckpt.save(iteration, state, key, config)
        eval_metrics = _evaluate(eval_fn, state, key, run_dir, iteration) if eval_fn else None
        return RunResult(state, key, iteration, history, eval_metrics)
    finally:
        ckpt.close()


def _evaluate(eval_fn, state, key, run_dir: Path, iteration: int):
    if eval_fn is None:
        return None
    metrics = _floats(eval_fn(state, jax.random.fold_in(key, iteration)))
    (run_dir / "eval.json").write_text(jsonio.dumps({"iteration": iteration, **metrics}, indent=2))
    return metrics


class _Progress:
    """A rich progress bar with iteration, best cost and steps/s (no-op when disabled)."""

    def __init__(self, options: RunOptions, start: int):
        self.options = options
        self.start = start
        self.best = math.inf
        self.mean = math.nan
        self.steps = 0.0
        self.t0 = time.perf_counter()
        self._progress = None

    def __enter__(self):
        if self.options.progress:
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

            self._progress = Progress(
                TextColumn("[bold]iteration"),
                MofNCompleteColumn(),
                BarColumn(),
                TextColumn("{task.fields[info]}"),
                TimeRemainingColumn(),
                transient=False,
            )
            self._progress.start()
            self._task = self._progress.add_task("run", total=self.options.iterations, completed=self.start, info="")
        return self

    def update(self, record: dict) -> None:
        cost_key, steps_key = self.options.cost_key, self.options.steps_key
        cost = record.get(cost_key) if cost_key else None
        if isinstance(cost, float) and math.isfinite(cost):
            self.best = min(self.best, cost)
        mean_key = self.options.mean_key
        mean = record.get(mean_key) if mean_key else None
        if isinstance(mean, float):
            self.mean = mean
        steps = record.get(steps_key) if steps_key else None
        if isinstance(steps, float):
            self.steps += steps
        if self._progress is not None:
            info = []
            if math.isfinite(self.best):
                info.append(f"best {cost_key} {self.best:.4g}")
            if not math.isnan(self.mean):
                info.append(f"mean {self.mean:.4g}")
            if self.steps:
                info.append(f"{self.steps / (time.perf_counter() - self.t0):.3g} steps/s")
            self._progress.update(self._task, advance=1, info="  ".join(info))

    def __exit__(self, *exc):
        if self._progress is not None:
            self._progress.stop()
        return False


# ---------------------------------------------------------------------------------------
# Metric writers besides metrics.jsonl


class _Writers:
    """The optional metric sinks of a run (TensorBoard, Weights & Biases), written per record."""

    def __init__(self, sinks: list[Any]):
        self.sinks = sinks

    def write(self, record: LogRecord) -> None:
        step = int(record["iteration"])  # type: ignore[arg-type]  # a scalar: run() writes it
        scalars = _scalars(record)
        for sink in self.sinks:
            sink.write(step, scalars)

    def __enter__(self) -> _Writers:
        return self

    def __exit__(self, *exc: Any) -> None:
        for sink in self.sinks:
            sink.close()


def _scalars(record: LogRecord) -> dict[str, float]:
    """The record as scalars: a vector metric as its mean and minimum over the finite entries."""
    out: dict[str, float] = {}
    for name, value in record.items():
        if name == "iteration":
            continue
        if isinstance(value, list):
            finite = [v for v in value if math.isfinite(v)]
            if finite:
                out[f"{name}/mean"] = float(np.mean(finite))
                out[f"{name}/min"] = float(np.min(finite))
        else:
            out[name] = float(value)
    return out


class _TensorBoard:
    """tensorboardX event files under ``run_dir/tensorboard``; a run resumed at iteration k
    purges the events of steps ≥ k (those of the interrupted run after its checkpoint)."""

    def __init__(self, run_dir: Path, start: int):
        from tensorboardX import SummaryWriter  # type: ignore[import-untyped]  # imported only when used

        # the suffix keeps a resumed run's file apart from the first one's when both start within
        # the same second (the file name holds the time in seconds)
        self.writer = SummaryWriter(
            logdir=str(run_dir / "tensorboard"), purge_step=start if start > 0 else None, filename_suffix=f".{start}"
        )

    def write(self, step: int, scalars: dict[str, float]) -> None:
        for name, value in scalars.items():
            self.writer.add_scalar(name, value, global_step=step)

    def close(self) -> None:
        self.writer.close()


class _Wandb:
    """A Weights & Biases run (``wandb.init(**kwargs, config=config)``); ``wandb.log`` per record."""

    def __init__(self, kwargs: dict, config: dict, run_dir: Path):
        try:
            import wandb  # type: ignore[import-not-found]  # optional: not a dependency
        except ImportError:
            raise ValueError(
                "wandb logging is enabled but the wandb package is not installed (pip install wandb)"
            ) from None
        self.run = wandb.init(**{"dir": str(run_dir), "config": config, **kwargs})

    def write(self, step: int, scalars: dict[str, float]) -> None:
        self.run.log(scalars, step=step)

    def close(self) -> None:
        self.run.finish()


def _open_writers(options: RunOptions, run_dir: Path, start: int, config: dict) -> _Writers:
    sinks: list[Any] = []
    if options.wandb is not None:
        sinks.append(_Wandb(options.wandb, config, run_dir))
    if options.tensorboard:
        sinks.append(_TensorBoard(run_dir, start))
    return _Writers(sinks)
