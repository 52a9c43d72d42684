"""scripts/distributed_trials.py: PMP learning trials sharded across two processes on the loopback address.

Two processes (one CPU device each) connect through ``jax.distributed.initialize`` on 127.0.0.1
and run 3 trials (padded to 4: two per process) of 2 generations; process 0 also runs the
one-device program of the same trials in its own process (``--check``: the one-process result,
no second JAX start-up) and writes both. The results must agree to float32 rounding (rtol 10⁻⁴;
they were bit-equal when measured), and process 1 must hold the same gathered results.
"""

from __future__ import annotations

import json
import os
import re
import socket
import subprocess
import sys
from pathlib import Path

from tests.conftest import with_fusion_emitters

ROOT = Path(__file__).resolve().parents[1]
SIZES = ["--trials", "3", "--generations", "2", "--popsize", "4", "--rollouts", "2"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_two_processes_equal_one(tmp_path):
    # one CPU device per process (a forced device count in the caller's flags would add more)
    # and XLA's default emitters: the agreement users get (tests/conftest.py, with_fusion_emitters)
    flags = with_fusion_emitters(os.environ.get("XLA_FLAGS", ""))
    flags = " ".join(f for f in flags.split() if "device_count" not in f)
    env = {**os.environ, "JAX_PLATFORMS": "cpu", "XLA_FLAGS": flags}
    out = tmp_path / "trials.json"
    base = [sys.executable, str(ROOT / "scripts" / "distributed_trials.py"), "--coordinator"]
    base += [f"127.0.0.1:{_free_port()}", "--num-processes", "2", *SIZES]
    procs = [
        subprocess.Popen(
            [*base, "--process-id", str(i), *(["--check", "--out", str(out)] if i == 0 else [])],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
            cwd=ROOT,
        )
        for i in range(2)
    ]
    outputs = []
    try:
        for p in procs:
            stdout, stderr = p.communicate(timeout=300)
            outputs.append(stdout)
            assert p.returncode == 0, stdout[-2000:] + stderr[-3000:]
    finally:
        for p in procs:  # only on failure: do not leave a process waiting for its peer
            if p.poll() is None:
                p.kill()
    result = json.loads(out.read_text())
    assert result["processes"] == 2 and result["devices"] == 2 and result["local_devices"] == 1
    assert len(result["best_f"]) == 3 and len(result["best_f"][0]) == 2
    check = result["check"]
    assert check["int_mismatches"] == 0 and check["max_tolerance_ratio"] <= 1.0, check
    # both processes hold the gathered results: the same final costs are printed by each
    finals = [re.search(r"best cost per trial (\[.*\])", text).group(1) for text in outputs]
    assert finals[0] == finals[1], finals
