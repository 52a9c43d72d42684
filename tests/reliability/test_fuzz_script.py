"""``scripts/fuzz.py --quick`` runs every target and writes its JSON report (the script's contract)."""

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
    code = script.main(["--quick", "--out", str(out)])
    report = json.loads(out.read_text())
    targets = report["targets"]
    assert {"cli.rollout", "cli.reproduce", "api.search", "api.aico", "api.gp"} <= set(targets)
    assert all(t["tried"] >= 1 for t in targets.values()), targets
    assert report["totals"]["tried"] == sum(t["tried"] for t in targets.values())
    assert code == 0 and report["totals"]["failed"] == 0, [t["failures"] for t in targets.values() if t["failed"]]
