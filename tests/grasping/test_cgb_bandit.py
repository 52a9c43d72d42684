"""The ``cgb-bandit`` reproduction (Kroemer et al. 2010 Sec. 4.1) runs end to end and writes its report.

A smoke configuration (2 reward functions; the baselines' tuning grids and 1000 trials, CGB's
55 trials) — it asserts that the report is complete, not that these numbers match the paper.
"""

from __future__ import annotations

import json

from mpjax.host import report
from tasks.experiments import ExperimentArgs, load_all


def test_cgb_bandit_smoke_writes_its_report(tmp_path):
    exp = load_all().get("cgb-bandit")
    result = exp.run(ExperimentArgs(quick=True, trials=2))
    folder, markdown = report.write(result, tmp_path, 1.0)
    results = json.loads((folder / "results.json").read_text())
    ids = {c["id"] for c in results["claims"]}
    assert {
        "table1-cgb",
        "table1-ucbc",
        "table1-zooming",
        "table1-cab1",
        "table1-order",
        "sec4.1.2-exploitation",
        "sec4.1.2-convergence",
        "sec4.1.2-zooming-best-1000",
    } <= ids
    for c in results["claims"]:
        assert c["paper"] is not None and c["ours"] is not None
    data = results["data"]
    assert data["n_functions"] == 2
    for name in ("CGB", "UCBC", "Zooming", "CAB1"):
        assert 0.0 <= data["first50"][name] <= 1.0
    assert len(data["cgb"]["mean_curve"]) == 55 and len(data["baseline_mean_curves"]["UCBC"]) == 1000
    assert set(data["tuned"]) == {"UCBC", "CAB1", "Zooming"}
    assert (folder / "fig8_reward.png").stat().st_size > 1000
    assert "Zooming" in markdown and "exploitation" in markdown
