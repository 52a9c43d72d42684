"""The quick via-point reproduction (thesis Ch. 8) runs end to end and writes its report.

It asserts that the report is complete, not that quick-mode numbers match the thesis.
"""

from __future__ import annotations

import json

from mpjax.host import report
from tasks.experiments import ExperimentArgs, load_all


def test_pmp_via_point_quick_writes_its_report(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # its checkpoints go to runs/ under the working directory
    exp = load_all().get("pmp-via-point")
    folder, markdown = report.write(exp.run(ExperimentArgs(quick=True, trials=2)), tmp_path / "out", 1.0)
    results = json.loads((folder / "results.json").read_text())
    ids = {c["id"] for c in results["claims"]}
    assert {"fig8.3-pmp-mean", "fig8.4-noise-speed", "table8.1-d1", "fig8.5-generalisation"} <= ids
    for c in results["claims"]:
        assert c["paper"] is not None and c["ours"] is not None
    for name in ("fig8_3", "fig8_4_noise", "fig8_4_no-noise", "fig8_5"):
        assert (folder / f"{name}.png").stat().st_size > 1000
    assert "PMP-CMA" in markdown
    assert (tmp_path / "runs" / "reproduce").is_dir()  # checkpoints of the learning runs
