"""The ``lawer`` reproduction (tasks/experiments/lawer.py): a smoke run writes results.json with claims."""

from __future__ import annotations

import dataclasses
import json
import shutil
import subprocess
import sys

import pytest

from mpjax.host import report
from tasks.experiments import ExperimentArgs, load_all, runs_under
from tasks.experiments import lawer as exp


def test_registered():
    names = load_all().names()
    assert "lawer" in names and all(f"lawer-{p}" in names for p in exp.PARTS)


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    """The SMOKE pendulum run on the analytic task (LAWER and CE-Tree): (report, its runs folder)."""
    runs = tmp_path_factory.mktemp("lawer-smoke")
    with runs_under(runs):
        return exp.run_parts(ExperimentArgs(quick=True, seed=0), ("pendulum",), mode=exp.SMOKE), runs


def test_smoke_pendulum_writes_results_with_claims(smoke, tmp_path, monkeypatch):
    rep, runs = smoke
    shutil.copytree(runs / exp.NAME, tmp_path / "runs")  # this test sets a learner's run aside below
    monkeypatch.setattr(exp, "RUNS", tmp_path / "runs")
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

    # --partial reads the same checkpoints, learns nothing: the same claims, nothing pending
    whole = exp.run_parts(ExperimentArgs(quick=True, seed=0, partial=True), ("pendulum",), mode=exp.SMOKE)
    assert whole.partial == "" and [c.to_json() for c in whole.claims] == [c.to_json() for c in rep.claims]
    # a learner not started: its claims are left out, the report names it and is marked partial
    for run in (tmp_path / "runs" / "smoke" / "pendulum-c2-0.005" / "CE-Tree").iterdir():
        run.rename(tmp_path / "set-aside")
    part = exp.run_parts(ExperimentArgs(quick=True, seed=0, partial=True), ("pendulum",), mode=exp.SMOKE)
    assert part.partial == "CE-Tree@c2=0.005 (not started)"
    ids = {c.id for c in part.claims}
    assert "fig4.1-c2=0.005-LAWER-swings" in ids and "fig4.1-c2=0.005-lawer~tree" not in ids
    folder, markdown = report.write(part, tmp_path / "partial", wall_time_s=1.0)
    res = json.loads((folder / "results.json").read_text())
    assert res["partial"] == part.partial and report.status(res)["mode"] == "quick, partial"
    assert "(partial)" in markdown.splitlines()[0]


_HOLD_LOCK = """
import fcntl, os, sys, time
fd = os.open(sys.argv[1], os.O_RDWR | os.O_CREAT)
fcntl.flock(fd, fcntl.LOCK_EX)
print("locked", flush=True)
time.sleep(120)
"""


def test_smoke_pendulum_on_the_mjx_twin(smoke, tmp_path):
    """``--backend mjx``: the same learner on ``pendulum-swingup-mjx`` (MJX physics, the analytic
    task's equations and scheme) learns what it learns on the analytic task — the first cycle's
    greedy return agrees to float32 rounding (later cycles drift apart by rounding: chaotic
    learning) — and reports under its own name and run folders."""
    mode = dataclasses.replace(exp.SMOKE, methods=("LAWER",))
    with runs_under(tmp_path):
        rep = exp.run_parts(ExperimentArgs(quick=True, seed=0, backend="mjx"), ("pendulum",), mode=mode)
    assert rep.experiment == "lawer-mjx" and rep.data["backend"] == "mjx"
    assert (tmp_path / "lawer" / "smoke-mjx" / "pendulum-c2-0.005" / "LAWER").is_dir()
    ids = {c.id for c in rep.claims}
    assert "fig4.1-c2=0.005-LAWER-swings" in ids and "fig4.1-c2=0.005-lawer~tree" not in ids
    ours = rep.data["pendulum"]["LAWER@c2=0.005"]["return_mean"]
    analytic = smoke[0].data["pendulum"]["LAWER@c2=0.005"]["return_mean"]
    assert ours[0] == pytest.approx(analytic[0], rel=1e-4)
    with pytest.raises(ValueError, match="puddle.*no MJX twin; parts with one: pendulum"):
        exp.run_parts(ExperimentArgs(quick=True, backend="mjx"), ("puddle",), mode=mode)


def test_partial_read_returns_the_finished_trials(tmp_path, monkeypatch):
    """An interrupted learner: read_learned gives its finished trials (a snapshot, while the run's
    folder is locked by a live learner), learn resumes it; the learning itself is faked."""
    import numpy as np

    from mpjax.host import runloop

    monkeypatch.setattr(exp, "RUNS", tmp_path / "runs")
    calls = []

    def fake_trials(keys, fixed, rand, method, params, cfg, vmap):
        calls.append(len(calls))
        if len(calls) == 3:
            raise KeyboardInterrupt  # killed during the third trial
        g, c, t = len(keys), cfg.n_cycles, cfg.horizon
        return {
            "return": np.full((g, c), -float(len(calls))),
            "actions": np.zeros((g, c, t, 1)),
            "observations": np.zeros((g, c, t, 2)),
            "wall_s": np.ones(g),
        }

    monkeypatch.setattr(exp.online, "run_trials", fake_trials)
    mode = dataclasses.replace(exp.SMOKE, vmap=False, trials=3)
    args = (exp.SETTINGS["pendulum"], "LAWER", mode, 0, "t")
    assert exp.read_learned(*args) is None  # nothing yet
    with pytest.raises(KeyboardInterrupt):
        exp.learn(*args)
    run_dir = next((tmp_path / "runs" / "t" / "LAWER").iterdir())
    with subprocess.Popen(  # a live learner in another process holds the folder's lock
        [sys.executable, "-c", _HOLD_LOCK, str(run_dir / runloop.LOCK_NAME)], stdout=subprocess.PIPE, text=True
    ) as holder:
        try:
            assert holder.stdout.readline().strip() == "locked"
            with pytest.raises(runloop.RunDirLocked):
                exp.learn(*args)
            got = exp.read_learned(*args)
        finally:
            holder.kill()
    assert got["trials"] == 3 and got["return"][:, -1].tolist() == [-1.0, -2.0]
    calls.clear()
    calls.append(0)  # the resumed run learns only the third trial (the fake gives it −2)
    assert exp.learn(*args)["return"][:, -1].tolist() == [-1.0, -2.0, -2.0]


def test_swing_count_and_smoothness():
    import numpy as np

    t = np.linspace(0, 1, 100)
    # back-swing then up: θ̇ negative, then positive, reaching the top at the end
    omega = np.where(t < 0.3, -2.0, 3.0)
    theta = np.where(t < 0.99, 2.0, 0.1)
    assert exp.swing_count(np.stack([theta, omega], 1)) == 1
    assert exp.swing_count(np.stack([np.full(100, 3.0), omega], 1)) == -1
    assert exp.smoothness(np.zeros((5, 10, 1))) == 0.0
    # the acrobot near upright on either side of θ₁'s wrap counts, a folded second link does not
    up = np.array([[np.pi - 0.1, 0.1, 0, 0], [-np.pi + 0.2, -0.2, 0, 0], [np.pi - 0.1, 1.0, 0, 0], [0, 0, 0, 0]])
    assert exp.steps_up(up) == 2
    # a 2-D puddle world episode: against the wall at x = 1 and at y = 0, free in between
    puddle = np.array([[1.0, 0.5, 0, 0], [0.5, 0.0, 0, 0], [0.5, 0.5, 0.1, 0], [0.999, 0.001, 0, 0]])
    assert exp.steps_at_wall(puddle) == 2


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: exp.run_parts(ExperimentArgs(quick=True), ("cartpole",)), "sub-experiment"),
        (lambda: exp.build(exp.SETTINGS["pendulum"], "CE-SVM", exp.SMOKE, _task()), "method"),
        (lambda: exp.build(exp.SETTINGS["pendulum"], "LAWER", exp.SMOKE, _task(), tau=0.0), "tau"),
        (lambda: exp.build(exp.SETTINGS["pendulum"], "LAWER", exp.SMOKE, _task(), tau=-1.0), "tau"),
        (lambda: exp.build(exp.SETTINGS["pendulum"], "LAWER", exp.SMOKE, _task(), kernel="exact"), "kernel"),
        (lambda: exp.learn(exp.SETTINGS["pendulum"], "LAWER", exp.SMOKE, 0, "t", kernal="dense"), "unknown keyword"),
    ],
)
def test_bad_input_raises(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def _task():
    from tasks import registry

    return registry.make("pendulum-swingup")


def test_acrobot_reason_reads_the_variants_tried(tmp_path):
    """The acrobot miss reason quotes every reading of scripts/lawer_variants.py from its
    JSON (final return, most steps up), and says nothing of them when none was run."""
    path = tmp_path / "variants.json"
    rows = {"goal-origin": {"final": [-1023.1], "steps_up": [0]}, "tau-16": {"final": [-677.8], "steps_up": [2]}}
    path.write_text(json.dumps({"variants": rows}))
    clause = exp._acrobot_variants(path)
    assert clause.startswith("; 2 readings the thesis leaves open do not make LAWER stay up")
    assert "goal-origin -1023, 0; tau-16 -678, 2 (one trial each" in clause
    assert exp._acrobot_variants(tmp_path / "none.json") == ""


def test_puddle_reason_names_the_walls_and_the_variants(tmp_path, monkeypatch):
    """The 3-D puddle miss reason: both curves, LAWER's steps against the wall at its best and its
    last cycle, and each reading of scripts/lawer_variants.py --setting puddle-3d."""
    path = tmp_path / "variants.json"
    rows = {
        "lower-bound": {"returns": [[-244.0, -29.5, -253.2]], "final": [-253.2], "at_wall": [49]},
        "tau-1": {
            "returns": [[-220.0, -23.0, -20.0], [-204.0, -22.0, -22.0]],
            "final": [-20.0, -22.0],
            "at_wall": [0, 1],
        },
    }
    path.write_text(json.dumps({"variants": rows}))
    monkeypatch.setattr(exp, "PUDDLE_3D_VARIANTS", path)
    r = {
        "cycles": {"LAWER": [-200.0, -60.0, -248.0], "CE-Tree": [-85.0, -20.0, -12.0]},
        "finals": {"LAWER": [-250.0, -246.0], "CE-Tree": [-12.0]},
        "at_wall": {"LAWER": [[10, 1, 41], [30, 3, 44]], "CE-Tree": [[2, 0, 0]]},
    }
    reason = exp._puddle_reason(r)
    assert "best -60 after cycle 2, then worse" in reason
    assert "push against the arena's wall (the boundary penalty, 5 a step) in 41–44 of 50 steps in the last" in reason
    assert "1–3 after cycle 2; CE-Tree's 0" in reason
    assert "2 readings the thesis leaves open (best cycle, final return, steps against a wall in the last cycle): " \
        "lower-bound -30, -253, 49; tau-1 -21, -21, 1 (2 trials) (one trial unless noted" in reason  # fmt: skip
    assert reason.endswith(
        "; LAWER holds its policy off the walls only under tau-1 (final -21), ending below CE-Tree's -12"
    )
    del r["at_wall"]  # (a report from before the wall counts)
    assert exp._puddle_reason(r).endswith("; cause not found")


def test_early_reason_names_both_curves():
    r = {"cycles": {"CE-Tree": [-190.0, -60.0, -20.0], "LAWER": [-110.0, -80.0, -30.0]},
         "finals": {"CE-Tree": [-20.0], "LAWER": [-31.0, -29.0]}}  # fmt: skip
    reason = exp._early_reason(lambda res: res["puddle-3d"])({"puddle-3d": r})
    assert reason == (
        "CE-Tree's greedy return per cycle -190, -60, -20 (1 trial(s)); LAWER's greedy return per cycle "
        "-110, -80, -30 (2 trial(s)); early = the mean over the first 1 of 3 cycles"
    )
    del r["cycles"]
    assert exp._early_reason(lambda res: res)(r) == ""
