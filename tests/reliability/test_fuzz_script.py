"""``scripts/fuzz.py --quick --only ...`` writes its JSON report, counts per target (the script's contract).

The targets themselves are fuzzed by test_fuzz_api.py and test_fuzz_cli.py; this checks the script's
selection, counting and report on four of them (the cheap ones: every target took 25 s of CI)."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

pytestmark = pytest.mark.reliability

ROOT = Path(__file__).resolve().parents[2]


def test_fuzz_script_quick_writes_counts_per_target(tmp_path):
    spec = importlib.util.spec_from_file_location("fuzz_script", ROOT / "scripts" / "fuzz.py")
    assert spec is not None and spec.loader is not None
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    out = tmp_path / "fuzz.json"
    wanted = ["cli.rollout", "cli.reproduce", "api.dmp", "api.lwr"]
    code = script.main(["--quick", "--only", ",".join(wanted), "--out", str(out)])
    report = json.loads(out.read_text())
    targets = report["targets"]
    assert sorted(targets) == sorted(wanted)
    assert all(t["tried"] >= 1 for t in targets.values()), targets
    assert report["totals"]["tried"] == sum(t["tried"] for t in targets.values())
    assert code == 0 and report["totals"]["failed"] == 0, [t["failures"] for t in targets.values() if t["failed"]]
