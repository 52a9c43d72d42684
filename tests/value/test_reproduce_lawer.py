"""The ``lawer`` reproduction (tasks/experiments/lawer.py): a smoke run writes results.json with claims."""

from __future__ import annotations

import json

import pytest

from mpjax.host import report
from tasks.experiments import ExperimentArgs, load_all
from tasks.experiments import lawer as exp


def test_registered():
    names = load_all().names()
    assert "lawer" in names and all(f"lawer-{p}" in names for p in exp.PARTS)


def test_smoke_pendulum_writes_results_with_claims(tmp_path, monkeypatch):
    monkeypatch.setattr(exp, "RUNS", tmp_path / "runs")
    rep = exp.run_parts(ExperimentArgs(quick=True, seed=0), ("pendulum",), mode=exp.SMOKE)
    folder, _ = report.write(rep, tmp_path / "out", wall_time_s=1.0)
    res = json.loads((folder / "results.json").read_text())
    ids = {c["id"] for c in res["claims"]}
    assert {"fig4.1-c2=0.005-lawer~tree", "fig4.1-c2=0.005-smooth", "fig4.1-c2=0.005-LAWER-swings"} <= ids
    assert res["quick"] is True and (folder / "fig4_1.png").exists()
    curve = res["data"]["pendulum"]["LAWER@c2=0.005"]
    assert len(curve["return_mean"]) == exp.SMOKE.n_cycles and len(curve["episodes"]) == exp.SMOKE.n_cycles
    # resumable: a second call finds every trial checkpointed and recomputes nothing
    again = exp.learn(
        exp.SETTINGS["pendulum"], "LAWER", exp.SMOKE, 0, "smoke/pendulum-c2-0.005", task_overrides={"c2": 0.005}
    )
    assert again["return"][:, -1].tolist() == pytest.approx(curve["return_final"])


def test_swing_count_and_smoothness():
    import numpy as np

    t = np.linspace(0, 1, 100)
    # back-swing then up: θ̇ negative, then positive, reaching the top at the end
    omega = np.where(t < 0.3, -2.0, 3.0)
    theta = np.where(t < 0.99, 2.0, 0.1)
    assert exp.swing_count(np.stack([theta, omega], 1)) == 1
    assert exp.swing_count(np.stack([np.full(100, 3.0), omega], 1)) == -1
    assert exp.smoothness(np.zeros((5, 10, 1))) == 0.0


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: exp.run_parts(ExperimentArgs(quick=True), ("cartpole",)), "sub-experiment"),
        (lambda: exp.build(exp.SETTINGS["pendulum"], "CE-SVM", exp.SMOKE, _task()), "method"),
        (lambda: exp.build(exp.SETTINGS["pendulum"], "LAWER", exp.SMOKE, _task(), tau=0.0), "tau"),
        (lambda: exp.build(exp.SETTINGS["pendulum"], "LAWER", exp.SMOKE, _task(), tau=-1.0), "tau"),
    ],
)
def test_bad_input_raises(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def _task():
    from tasks import registry

    return registry.make("pendulum-swingup")
