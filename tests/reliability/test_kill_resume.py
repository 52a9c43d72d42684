"""Kill and resume, damaged checkpoints, the run lock, a full disk (issue 26, item 2), and
same-seed determinism of a quick reproduction (item 5).

The fast CI part of ``scripts/kill_resume.py``: SIGKILLs of the small run-loop learner
(``tests/runloop_job.py``, some the moment orbax's temporary checkpoint folder appears) and of
the quickest reproduction (``balance-push --quick``), each resumed and compared with an
uninterrupted run, bit-identical; then unit tests of :class:`mpjax.host.runloop.Checkpointer`'s
integrity check, :class:`~mpjax.host.runloop.RunLock` and a failed checkpoint write.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest

from mpjax import cli
from mpjax.host import runloop
from tests import runloop_job as job
from tests.reliability import kill_resume as kr

pytestmark = pytest.mark.reliability

# the run-loop learner: 40 iterations, a checkpoint every 5, slowed so that kills land mid-run
JOB = kr.Target(
    "runloop-job",
    ("-m", "tests.runloop_job", "--run-dir", "{out}/run", "--iterations", "40", "--delay", "0.03", "--resume"),
    "run/eval.json",
)


def _in_process(run_dir: Path, iterations: int, resume: bool = False) -> runloop.RunResult:
    options = runloop.RunOptions(run_dir, iterations, checkpoint_every=5, resume=resume, progress=False)
    return runloop.run(jax.random.PRNGKey(42), job.learner_step, job.initial_state(), options, config=job.CONFIG)


def _same_state(a: runloop.RunResult, b: runloop.RunResult) -> None:
    for x, y in zip(jax.tree.leaves((a.state, a.key)), jax.tree.leaves((b.state, b.key)), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    assert a.history == b.history and a.iteration == b.iteration


# ---------------------------------------------------------------------------------------
# SIGKILL and resume


def test_runloop_job_survives_kills_during_checkpoint_writes(tmp_path):
    """Both kills the moment orbax's temporary folder appears (``tests/test_runloop.py`` kills at a time)."""
    reference_dir = tmp_path / "reference"
    options = runloop.RunOptions(reference_dir, 40, checkpoint_every=5, progress=False)
    runloop.run(
        jax.random.PRNGKey(42), job.learner_step, job.initial_state(), options, config=job.CONFIG, eval_fn=job.evaluate
    )
    reference = json.loads((reference_dir / "eval.json").read_text())
    report = kr.kill_campaigns(JOB, tmp_path / "kills", reference, clean_wall_s=10.0, kills=2, write_every=1)
    assert report["kills"] >= 2 and report["kills_during_write"] >= 2, report
    assert report["all_identical"], report["campaigns"]


def test_quick_reproduction_killed_and_rerun_is_bit_identical(tmp_path):
    """``balance-push --quick`` (no checkpoints: a rerun starts afresh) killed once and run again
    equals its uninterrupted run: kill safety, and same-seed determinism (item 5) across processes."""
    target = kr.Target.reproduction("balance-push")
    clean = kr.run_clean(target, tmp_path / "clean")
    assert clean["rc"] == 0 and clean["result"]["data"], clean["stderr"]
    report = kr.kill_campaigns(target, tmp_path / "kills", clean["result"], clean["wall_s"], kills=1, checkpoints=False)
    assert report["kills"] >= 1 and report["all_identical"], report["campaigns"]


def test_canonical_drops_timings_only():
    result = {"wall_time_s": 3.0, "commit": "x", "data": {"cost": 1.5, "fit_wall_s": 2.0, "run_s": 1, "runs": [0.5]}}
    assert kr.canonical(result) == {"data": {"cost": 1.5, "runs": [0.5]}}
    assert kr.differences({"a": [1.0, 2.0]}, {"a": [1.0, 2.5]}) == ["a[1]: 2.0 != 2.5"]


# ---------------------------------------------------------------------------------------
# damaged checkpoints


def _damage(step_dir: Path, how: str) -> None:
    files = sorted(
        (p for p in step_dir.rglob("*") if p.is_file() and p.stat().st_size > 8), key=lambda p: -p.stat().st_size
    )
    target = files[0]
    data = target.read_bytes()
    if how == "truncated":
        target.write_bytes(data[: len(data) // 2])
    elif how == "overwritten":  # same size, other bytes: only the manifest's sha256 sees it
        target.write_bytes(bytes(b ^ 0x5A for b in data))
    elif how == "unlisted":  # no manifest (killed after orbax's rename, or an older mpjax): orbax must fail to read
        (step_dir / runloop.MANIFEST_NAME).unlink()
        shutil.rmtree(next(p for p in step_dir.iterdir() if p.is_dir()))


@pytest.mark.parametrize("how", ["truncated", "overwritten", "unlisted"])
def test_damaged_latest_checkpoint_is_set_aside_and_the_previous_one_used(tmp_path, capfd, how):
    reference = _in_process(tmp_path / "reference", 15)
    run_dir = tmp_path / "run"
    _in_process(run_dir, 10)  # steps 5 and 10
    _damage(run_dir / "checkpoints" / "10", how)
    with (run_dir / "metrics.jsonl").open("a") as log:  # and a log line cut short by the kill
        log.write('{"iteration": 10, "co')
    capfd.readouterr()
    resumed = _in_process(run_dir, 15, resume=True)
    err = capfd.readouterr().err
    assert "checkpoint 10" in err and "damaged" in err and "using checkpoint 5 instead" in err, err
    assert "line 11 is incomplete" in err
    _same_state(resumed, reference)
    assert [p.name.split("-")[0] for p in (run_dir / "checkpoints-corrupt").iterdir()] == ["10"]
    assert runloop.Checkpointer(run_dir / "checkpoints").verify(15) is None


def test_all_checkpoints_damaged_starts_afresh(tmp_path, capfd):
    run_dir = tmp_path / "run"
    first = _in_process(run_dir, 5)
    _damage(run_dir / "checkpoints" / "5", "truncated")
    again = _in_process(run_dir, 5, resume=True)
    assert "no earlier checkpoint: starting afresh" in capfd.readouterr().err
    _same_state(again, first)


# ---------------------------------------------------------------------------------------
# the lock


def _hold_lock(folder: Path) -> subprocess.Popen:
    """A second process holding ``folder``'s run lock until killed."""
    code = (
        "import sys, time; from mpjax.host.runloop import RunLock; "
        f"RunLock({str(folder)!r}).acquire(); print('held', flush=True); time.sleep(120)"
    )
    proc = subprocess.Popen([sys.executable, "-c", code], env=kr.environment(), stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None and proc.stdout.readline().strip() == "held"
    return proc


def test_second_run_on_the_same_folder_gets_one_line_and_a_dead_owners_lock_is_taken_over(tmp_path, capsys):
    out = tmp_path / "out"
    owner = _hold_lock(out)
    try:
        code = cli.main(["reproduce", "balance-push", "--quick", "--out", str(out)])
        err = capsys.readouterr().err
        assert code == 2 and err.count("\n") == 1, err
        assert f"in use by process {owner.pid}" in err and str(out) in err
        with pytest.raises(runloop.RunDirLocked, match=str(owner.pid)):
            _in_process(out, 5)
        assert not (out / "balance-push").exists() and not (out / "checkpoints").exists()  # nothing written
    finally:
        owner.send_signal(signal.SIGKILL)
        owner.wait()
        assert owner.stdout is not None
        owner.stdout.close()
    assert (out / runloop.LOCK_NAME).read_text().strip() == str(owner.pid)  # left behind by the dead owner
    result = _in_process(out, 5)
    assert f"taking over the stale lock of process {owner.pid}" in capsys.readouterr().err
    assert result.iteration == 5 and (out / runloop.LOCK_NAME).read_text() == ""  # released
    with runloop.RunLock(out), runloop.RunLock(out):  # re-entrant in one process
        assert (out / runloop.LOCK_NAME).read_text().strip() == str(os.getpid())


# ---------------------------------------------------------------------------------------
# a full disk


def test_failed_checkpoint_write_is_one_line_and_keeps_the_last_good_one(tmp_path, monkeypatch):
    """ENOSPC simulated at the last write of a step (its manifest); the tmpfs test below fills a real disk."""
    run_dir = tmp_path / "run"
    real = runloop.Checkpointer._write_manifest

    def full_disk_after_5(self, step):
        if step > 5:
            raise OSError(28, os.strerror(28), str(self.directory / str(step)))
        real(self, step)

    monkeypatch.setattr(runloop.Checkpointer, "_write_manifest", full_disk_after_5)
    with pytest.raises(runloop.CheckpointWriteError) as err:
        _in_process(run_dir, 10)
    message = str(err.value)
    assert "\n" not in message and "No space left on device (errno 28)" in message
    assert "last good checkpoint (step 5) is intact" in message
    assert sorted(p.name for p in (run_dir / "checkpoints").iterdir()) == ["5"]  # step 10's leftovers removed
    monkeypatch.undo()
    assert _in_process(run_dir, 10, resume=True).iteration == 10


TMPFS_JOB = """
import sys, jax, jax.numpy as jnp
from mpjax.host import runloop
folder = sys.argv[1]
state = jax.random.normal(jax.random.PRNGKey(0), (150_000,))  # 0.6 MB a checkpoint, 1 MB of disk
step = jax.jit(lambda s, k: (s + 1.0, {"cost": s[0]}))
options = runloop.RunOptions(folder + "/run", 10, checkpoint_every=1, progress=False, keep=5)
try:
    runloop.run(jax.random.PRNGKey(1), step, state, options)
except runloop.CheckpointWriteError as err:
    print("ERROR", err)
restored = runloop.Checkpointer(folder + "/run/checkpoints").restore(state, jax.random.PRNGKey(1))
print("RESTORED", restored[2], bool((restored[0] == state + 1.0).all()))
"""


def test_full_tmpfs_gives_one_line_and_keeps_the_last_good_checkpoint(tmp_path):
    if shutil.which("unshare") is None:
        pytest.skip("no unshare(1) to mount a private tmpfs")
    mount = tmp_path / "disk"
    mount.mkdir()
    script = tmp_path / "job.py"
    script.write_text(TMPFS_JOB)
    shell = f"mount -t tmpfs -o size=1m none {mount} && echo MOUNTED && exec {sys.executable} {script} {mount}"
    proc = subprocess.run(
        ["unshare", "-r", "-m", "sh", "-c", shell], env=kr.environment(), capture_output=True, text=True, timeout=120
    )
    if "MOUNTED" not in proc.stdout:  # no user namespaces or no tmpfs here (unshare or mount refused)
        pytest.skip(f"cannot mount a private tmpfs here: {proc.stderr.strip()[-200:]}")
    lines = proc.stdout.splitlines()
    error = next(line for line in lines if line.startswith("ERROR"))
    assert "cannot write checkpoint 2" in error and "No space left on device (errno 28)" in error, proc.stdout
    assert "last good checkpoint (step 1) is intact" in error
    assert "RESTORED 1 True" in lines, proc.stdout + proc.stderr[-2000:]
    # orbax's absl ERROR tracebacks are muted; a tensorstore callback that finds orbax's event
    # loop already closed may still print "RuntimeError: Event loop is closed" (third-party, after
    # the failure): not asserted
