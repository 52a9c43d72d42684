import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import jax
import numpy as np
import pytest

from mpjax.host.runloop import RunOptions, run
from tests import runloop_job as job

ROOT = Path(__file__).resolve().parents[1]


def _run_in_process(run_dir, iterations, resume=False, eval_only=False, config=job.CONFIG):
    return run(
        jax.random.PRNGKey(42),
        job.learner_step,
        job.initial_state(),
        RunOptions(run_dir, iterations, checkpoint_every=5, resume=resume, eval_only=eval_only, progress=False),
        config=config,
        eval_fn=job.evaluate,
    )


def test_killed_run_resumes_bit_identically(tmp_path):
    reference = _run_in_process(tmp_path / "reference", 40)
    run_dir = tmp_path / "killed"
    path = os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH", "")) if p)
    env = {**os.environ, "PYTHONPATH": path, "JAX_PLATFORMS": "cpu"}
    log = tmp_path / "job.log"
    with log.open("w") as out:
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "tests.runloop_job",
                "--run-dir",
                str(run_dir),
                "--iterations",
                "40",
                "--delay",
                "0.05",
                "--no-progress",
            ],
            cwd=ROOT,
            env=env,
            stdout=out,
            stderr=subprocess.STDOUT,
        )
    ckpts = run_dir / "checkpoints"
    deadline = time.time() + 120
    while time.time() < deadline:
        steps = [int(p.name) for p in ckpts.glob("*") if p.name.isdigit()] if ckpts.exists() else []
        if steps and max(steps) >= 10:
            break
        if proc.poll() is not None:
            pytest.fail(f"job ended early: {log.read_text()[-2000:]}")
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done_before = max(int(p.name) for p in ckpts.glob("*") if p.name.isdigit())
    assert 10 <= done_before < 40

    # resume through the command-line flags, in a second process
    proc = subprocess.run(
        [sys.executable, "-m", "tests.runloop_job", "--run-dir", str(run_dir), "--iterations", "40", "--resume"],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    resumed = _run_in_process(run_dir, 40, eval_only=True)  # loads the final checkpoint only
    assert resumed.iteration == 40
    for a, b in zip(jax.tree.leaves(resumed.state), jax.tree.leaves(reference.state), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    np.testing.assert_array_equal(np.asarray(resumed.key), np.asarray(reference.key))
    lines = [json.loads(x) for x in (run_dir / "metrics.jsonl").read_text().splitlines()]
    assert [r["iteration"] for r in lines] == list(range(40))
    ref_lines = [json.loads(x) for x in (tmp_path / "reference" / "metrics.jsonl").read_text().splitlines()]
    assert [r["cost"] for r in lines] == [r["cost"] for r in ref_lines]


def test_eval_only_and_config_mismatch(tmp_path):
    result = _run_in_process(tmp_path / "r", 10)
    assert result.eval_metrics["mean_cost"] < 20.0
    evaluated = _run_in_process(tmp_path / "r", 10, eval_only=True)
    assert evaluated.history == [] and evaluated.iteration == 10
    assert evaluated.eval_metrics == pytest.approx(result.eval_metrics)
    assert json.loads((tmp_path / "r" / "eval.json").read_text())["iteration"] == 10
    resumed = _run_in_process(tmp_path / "r", 15, resume=True)  # history: the log's 10 iterations, then 5 new
    assert [r["iteration"] for r in resumed.history] == list(range(15)) and resumed.history[:10] == result.history
    with pytest.raises(ValueError, match="config"):
        _run_in_process(tmp_path / "r", 20, resume=True, config={**job.CONFIG, "decay": 0.5})
    with pytest.raises(FileNotFoundError):
        _run_in_process(tmp_path / "empty", 10, eval_only=True)
    with pytest.raises(ValueError, match="iterations=-1"):
        RunOptions(tmp_path, -1)
