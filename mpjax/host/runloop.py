"""Host-side run loop for learners: progress bar, JSONL metrics, checkpoints, resume.

The library cores are pure ``step(state, key) -> (state, metrics)`` functions; this module
is the one place that iterates them on the host:

* a rich progress bar (iteration, best and mean cost, env steps/s);
* ``metrics.jsonl`` in the run directory, one line per iteration; optionally TensorBoard event
  files (``tensorboard/``, tensorboardX; a resumed run purges the events after its checkpoint)
  and a Weights & Biases run (off by default; ``wandb`` is imported only when enabled);
* periodic checkpoints of the full learner state, the PRNG key, the iteration and the run
  config with orbax-checkpoint. Orbax writes each checkpoint to a temporary directory and
  renames it when complete, so a kill mid-write never corrupts the last good checkpoint; each
  finished step also gets a sha256 manifest, so a step damaged later (truncated, overwritten)
  is detected on resume, set aside with a notice, and the previous good one used
  (:class:`Checkpointer`); a write that fails (a full disk) is one clear
  :class:`CheckpointWriteError` and leaves the earlier steps intact;
* one process per run directory: :func:`run` holds :class:`RunLock` (``.mpjax-lock`` with the
  owner's pid); a second process gets :class:`RunDirLocked` naming it, and the lock of a
  killed process is taken over (``mpjax reproduce`` locks its ``--out`` the same way);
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
import contextlib
import dataclasses
import json
import logging
import math
import os
import re
import shutil
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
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


class RunDirLocked(RuntimeError):
    """Another live process holds the run folder's lock (:class:`RunLock`)."""


class CheckpointWriteError(RuntimeError):
    """A checkpoint (or the metrics log) could not be written, e.g. a full disk; the last good
    checkpoint is intact. The message is one line: the folder, the step, the OS error."""


LOCK_NAME = ".mpjax-lock"
MANIFEST_NAME = "mpjax-manifest.json"  # inside a step folder: size and sha256 of each file
CORRUPT_DIR = "corrupt"  # DIR-corrupt/ beside a checkpoint DIR: steps that failed their check

# This process's locks, path -> depth: a run inside a command that already holds the folder
# (``flock`` locks are per open file, so a second open in the same process would fail).
_HELD: dict[Path, list] = {}


def _note(message: str) -> None:
    """A one-line notice of the host side (recovery, stale lock): to stderr, never a warning
    (the test suite turns warnings into errors; these are expected events)."""
    print(f"mpjax: {message}", file=sys.stderr, flush=True)


class RunLock:
    """An exclusive lock of a folder for one process: ``FOLDER/.mpjax-lock`` holds the owner's pid.

    The lock itself is an ``flock`` on that file, which the kernel drops when the owner dies
    (SIGKILL included), so a lock file left by a dead process is stale and is taken over (with
    a notice); a live owner makes :meth:`acquire` raise :class:`RunDirLocked` naming its pid.
    Released locks leave an empty file (unlinking it would let two processes lock two inodes).
    Re-entrant within a process. POSIX only (``fcntl``).
    """

    def __init__(self, folder: str | os.PathLike):
        self.folder = Path(folder).absolute()
        self.path = self.folder / LOCK_NAME

    def acquire(self) -> RunLock:
        import fcntl

        held = _HELD.get(self.path)
        if held is not None:
            held[1] += 1
            return self
        self.folder.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            owner = os.pread(fd, 64, 0).decode(errors="replace").strip() or "unknown"
            os.close(fd)
            raise RunDirLocked(
                f"{self.folder} is in use by process {owner} (lock {self.path}); "
                "wait for it to finish or choose another folder"
            ) from None
        previous = os.pread(fd, 64, 0).decode(errors="replace").strip()
        if previous and previous != str(os.getpid()):
            _note(f"{self.folder}: taking over the stale lock of process {previous} (no longer running)")
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        _HELD[self.path] = [fd, 1]
        return self

    def release(self) -> None:
        held = _HELD.get(self.path)
        if held is None:
            return
        held[1] -= 1
        if held[1] == 0:
            del _HELD[self.path]
            os.ftruncate(held[0], 0)
            os.close(held[0])  # closing drops the flock

    def __enter__(self) -> RunLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


def _digest(path: Path) -> str:
    import hashlib

    with path.open("rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


def _write_failure(err: BaseException) -> str | None:
    """The I/O failure behind ``err``, as ``"strerror (errno N)"``, or None if it is not one.

    Orbax's writers fail in two ways: an ``OSError`` (Python's files), or tensorstore's
    ``ValueError("RESOURCE_EXHAUSTED: ... [os_error_code='28']")`` from its writer threads.
    """
    seen: BaseException | None = err
    for _ in range(20):
        if seen is None:
            break
        if isinstance(seen, OSError):
            return f"{seen.strerror or seen} (errno {seen.errno})"
        found = re.search(r"os_error_code='?(\d+)", str(seen))
        if found:
            code = int(found.group(1))
            return f"{os.strerror(code)} (errno {code})"
        seen = seen.__cause__ or seen.__context__
    return None


@contextlib.contextmanager
def _quiet_orbax_threads() -> Iterator[None]:
    """Mute absl's ERROR tracebacks of orbax's writer threads during a save: the failure is
    raised in the caller too, and :meth:`Checkpointer.save` turns a write failure into one line."""
    absl = logging.getLogger("absl")
    drop = logging.Filter("absl-never-matches")  # a named filter passes only its own logger's records
    absl.addFilter(drop)
    try:
        yield
    finally:
        absl.removeFilter(drop)


class Checkpointer:
    """Orbax checkpoints of ``{state, key, iteration}`` plus the run config (JSON), checked.

    Orbax writes a step to a temporary folder and renames it when complete (a kill mid-write
    leaves no half step). On top of that each finished step gets a manifest (size and sha256
    of its files, written atomically after orbax's rename), so that a step damaged later — a
    truncated or overwritten file — is detected on :meth:`restore`, set aside under
    ``checkpoints-corrupt/`` (beside the steps' folder) with a notice, and the previous good
    step is used. A step without a manifest (killed between orbax's rename and the manifest,
    or written by an older mpjax) is checked by restoring it. A failed write (a full disk) raises
    :class:`CheckpointWriteError` and leaves the earlier steps as they were.
    """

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
        """Write step ``iteration``; raises :class:`CheckpointWriteError` when it cannot."""
        ocp = self._ocp
        payload = {
            "state": _to_host(state),
            "key": np.asarray(_raw_key(key)),
            "iteration": np.asarray(iteration, np.int64),
        }
        try:
            with _quiet_orbax_threads():
                self.manager.save(
                    iteration,
                    args=ocp.args.Composite(payload=ocp.args.StandardSave(payload), config=ocp.args.JsonSave(config)),
                )
                self.manager.wait_until_finished()
            self._write_manifest(iteration)
        except Exception as err:
            failure = _write_failure(err)
            if failure is None:
                raise
            self._discard(iteration)
            good = [s for s in self.manager.all_steps() if s != iteration]
            kept = f"the last good checkpoint (step {max(good)}) is intact" if good else "no earlier checkpoint"
            where = f"checkpoint {iteration} in {self.directory}"
            raise CheckpointWriteError(f"cannot write {where}: {failure}; {kept}") from None

    def _step_dir(self, step: int) -> Path:
        return self.directory / str(step)

    def _write_manifest(self, step: int) -> None:
        folder = self._step_dir(step)
        files = sorted(p for p in folder.rglob("*") if p.is_file() and p.name != MANIFEST_NAME)
        manifest = {str(p.relative_to(folder)): [p.stat().st_size, _digest(p)] for p in files}
        tmp = folder / (MANIFEST_NAME + ".tmp")
        with tmp.open("w") as f:
            json.dump(manifest, f)
            f.flush()
            os.fsync(f.fileno())
        tmp.replace(folder / MANIFEST_NAME)

    def verify(self, step: int) -> str | None:
        """What is wrong with step ``step``'s files per its manifest (None: nothing found, or no manifest)."""
        folder = self._step_dir(step)
        path = folder / MANIFEST_NAME
        if not path.exists():
            return None
        try:
            manifest = json.loads(path.read_text())
        except (OSError, ValueError) as err:
            return f"unreadable manifest ({err})"
        for name, (size, digest) in manifest.items():
            file = folder / name
            if not file.is_file():
                return f"{name} is missing"
            if file.stat().st_size != size:
                return f"{name} has {file.stat().st_size} bytes, {size} written"
            if _digest(file) != digest:
                return f"{name} differs from what was written (sha256)"
        return None

    def _discard(self, step: int) -> None:
        """Remove a failed write's leftovers (orbax's temporary folder or a partial step)."""
        import shutil

        for leftover in self.directory.glob(f"{step}*"):
            if leftover.name == str(step) or leftover.name.startswith(f"{step}.orbax-checkpoint-tmp"):
                shutil.rmtree(leftover, ignore_errors=True)
        self.manager.reload()

    def _set_aside(self, step: int, problem: str) -> None:
        target = self.directory.parent / f"{self.directory.name}-{CORRUPT_DIR}" / f"{step}-{time.time_ns()}"
        target.parent.mkdir(parents=True, exist_ok=True)
        os.replace(self._step_dir(step), target)
        self.manager.reload()
        _note(f"checkpoint {step} in {self.directory} is damaged ({problem}); moved to {target}")

    def restore(self, state_like: PyTree, key_like: Key, iteration: int | None = None) -> tuple[PyTree, Key, int, Any]:
        """Returns ``(state, key, iteration, config)`` of a checkpoint: step ``iteration``, or by
        default the latest good one (damaged later steps are set aside with a notice)."""
        if iteration is not None:
            problem = self.verify(iteration)
            if problem is not None:
                raise ValueError(f"checkpoint {iteration} in {self.directory} is damaged: {problem}")
            return self._restore(iteration, state_like, key_like)
        for step in sorted(self.manager.all_steps(), reverse=True):
            problem = self.verify(step)
            if problem is None:
                try:
                    restored = self._restore(step, state_like, key_like)
                except Exception as err:  # unreadable by orbax: a damaged step, whatever the error
                    problem = f"{type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''}"[:300]
                else:
                    return restored
            self._set_aside(step, problem)
            others = [s for s in self.manager.all_steps() if s < step]
            _note(f"using checkpoint {max(others)} instead" if others else "no earlier checkpoint: starting afresh")
        raise FileNotFoundError(f"no checkpoint in {self.directory}")

    def _restore(self, step: int, state_like: PyTree, key_like: Key) -> tuple[PyTree, Key, int, Any]:
        ocp = self._ocp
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
        learner (``mpjax render``). By default the latest step that passes :meth:`verify` (a reader
        leaves damaged steps where they are); a damaged step asked for by ``iteration`` is a ValueError."""
        ocp = self._ocp
        if iteration is None:
            good = [s for s in sorted(self.manager.all_steps(), reverse=True) if self.verify(s) is None]
            if not good:
                raise FileNotFoundError(f"no good checkpoint in {self.directory}")
            step = good[0]
        else:
            problem = self.verify(iteration)
            if problem is not None:
                raise ValueError(f"checkpoint {iteration} in {self.directory} is damaged: {problem}")
            step = iteration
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
    kept = []
    for number, line in enumerate(path.read_text().splitlines(), 1):
        try:
            record = json.loads(line) if line else None
        except ValueError:  # a line cut short by a kill or a full disk: the checkpoint covers less
            _note(f"{path}: line {number} is incomplete ({line[:40]!r}...); dropped")
            continue
        if record is not None and record["iteration"] < iteration:
            kept.append(line)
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
      RunDirLocked: another live process runs in ``options.run_dir`` (:class:`RunLock`).
      CheckpointWriteError: a checkpoint or the log could not be written (a full disk); the
        last good checkpoint is intact.
    """
    config = dict(config or {})
    run_dir = Path(options.run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    with RunLock(run_dir):  # a second process on this folder stops here (RunDirLocked)
        return _run_locked(key, step_fn, init_state, options, run_dir, config, eval_fn)


def read_snapshot(
    key: Key, step_fn: StepFn, init_state: PyTree, options: RunOptions, *, config: dict | None = None
) -> tuple[RunResult, list[dict]] | None:
    """The latest checkpoint of ``options.run_dir`` and the metrics records it covers, read from a
    copy of the folder, running nothing (``mpjax reproduce NAME --partial``).

    A copy, because a learner may hold the folder (its lock) and be writing a step: orbax renames
    a finished step into place and the manifest check sets a half-copied one aside, so the copy
    yields the last complete step.

    Returns:
      (the :class:`RunResult` of an ``eval_only`` read — its ``state`` and ``iteration`` —, the
      first ``iteration`` records of ``metrics.jsonl``), or None when the folder has no checkpoint.

    Raises:
      ValueError: the checkpoint's config differs from ``config``.
    """
    run_dir = Path(options.run_dir)
    if not (run_dir / "checkpoints").is_dir():
        return None
    with tempfile.TemporaryDirectory() as tmp:
        snapshot = Path(tmp) / "run"
        shutil.copytree(run_dir, snapshot, ignore=shutil.ignore_patterns(LOCK_NAME))
        read = dataclasses.replace(options, run_dir=snapshot, resume=False, eval_only=True)
        try:
            result = run(key, step_fn, init_state, read, config=config)
        except FileNotFoundError:  # no complete step
            return None
        log = snapshot / "metrics.jsonl"
        lines = log.read_text().splitlines() if log.exists() else []
    return result, [json.loads(line) for line in lines[: result.iteration]]


def _run_locked(key, step_fn, init_state, options: RunOptions, run_dir: Path, config: dict, eval_fn) -> RunResult:
    log_path = run_dir / "metrics.jsonl"
    ckpt = Checkpointer(run_dir / "checkpoints", keep=options.keep)
    state, iteration = init_state, 0
    try:
        if options.resume or options.eval_only:
            try:  # the latest good checkpoint: damaged ones are set aside with a notice
                state, key, iteration, stored = ckpt.restore(init_state, key)
            except FileNotFoundError:
                if options.eval_only:
                    raise FileNotFoundError(f"--eval-only: no checkpoint in {ckpt.directory}") from None
            else:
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
                try:
                    log.write(jsonio.dumps(record) + "\n")
                    log.flush()
                except OSError as err:  # a full disk: one clear line; the checkpoints are untouched
                    raise CheckpointWriteError(
                        f"cannot write {log_path}: {err.strerror or err} (errno {err.errno}); "
                        f"the last good checkpoint ({ckpt.latest()}) is intact"
                    ) from err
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
