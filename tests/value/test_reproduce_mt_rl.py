"""The ``mt-rl`` reproduction (tasks/experiments/mt_rl.py): a smoke run writes results.json with claims, resumable."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mpjax.host import report
from tasks.experiments import ExperimentArgs, load_all
from tasks.experiments import lawer as ch4
from tasks.experiments import mt_rl as exp


def test_registered():
    names = load_all().names()
    assert exp.NAME in names and all(p in names for p in exp.PARTS)


def test_smoke_swingup_writes_results_and_resumes(tmp_path, monkeypatch):
    monkeypatch.setattr(exp, "RUNS", tmp_path / "runs")
    monkeypatch.setattr(ch4, "RUNS", tmp_path / "runs-flat")
    rep = exp.run_parts(ExperimentArgs(quick=True, seed=0), ("mt-swingup",), mode=exp.SMOKE)
    folder, _ = report.write(rep, tmp_path / "out", wall_time_s=1.0)
    res = json.loads((folder / "results.json").read_text())
    ids = {c["id"] for c in res["claims"]}
    assert {"fig7.2b-mt-best", "fig7.2b-mt-above-flat", "fig7.2-flat-early", "fig7.1-fewer-swings"} <= ids
    assert "fig7.2-tree-efficient" not in ids  # no tree kernel in the smoke mode
    assert (folder / "fig7_1_torques.png").exists() and (folder / "fig7_2_learning_curves.png").exists()
    best = res["data"]["mt-swingup"]["c2=0.075/MT-gauss"]["best"]
    assert np.isfinite(best)
    # resumable: every trial is checkpointed, a second call recomputes nothing
    again = exp.learn(exp.SWINGUP, "gauss", exp.SMOKE, 0, "swingup-c2=0.075", c2=0.075)
    assert exp.best(again) == pytest.approx(best)


def test_measures():
    names = exp.SWINGUP.library.names
    seq, valid = np.asarray([0, 3, 4, 1, 2, 5, 0]), np.asarray([1, 1, 1, 1, 1, 1, 0], bool)
    assert exp.peak_count(seq, valid, names) == 4
    assert exp.fewer_swings({"0.005": 4.0, "0.025": 2.0, "0.075": 2.0})
    assert not exp.fewer_swings({"0.005": 2.0, "0.075": 2.0})
    curve = {"return": np.asarray([[-3.0, -2.0], [-5.0, -1.0]]), "episodes": np.asarray([10, 20])}
    assert exp.best(curve) == -1.5 and exp.return_at(curve, 15) == -4.0 and exp.return_at(curve, 5) == -4.0


def test_bad_part_raises():
    with pytest.raises(ValueError, match="sub-experiment"):
        exp.run_parts(ExperimentArgs(quick=True), ("mt-cartpole",))


def test_balance_on_the_mjx_twin_collects_what_the_analytic_task_does():
    """``mpjax reproduce mt-balance2 --backend mjx``: the learner's collection on
    ``balance-2link-mjx`` (MJX integrates the same equations and applies the push) returns the
    analytic task's episodes, exploration noise included."""
    import jax

    from mpjax import sim
    from mpjax.primitives import smdp
    from mpjax.value import mt_fqi

    setting = exp.balance_setting()
    cfg, params = exp.learner_config(setting, exp.SMOKE, "gauss"), setting.params()
    returns = {}
    for backend in exp.BACKENDS:
        task = exp.with_force(exp.balance_task(backend), 20.0)
        assert isinstance(task, sim.MirrorTask) == (backend == "mjx")
        model = mt_fqi.init_learner(cfg, params, setting.library, task).model
        episodes = mt_fqi.collect(
            jax.random.PRNGKey(3), task, setting.library, cfg, params, model, 2,
            executor_config=smdp.ExecutorConfig(max_segments=2),
        )  # fmt: skip
        returns[backend] = np.asarray(episodes.trajectory.episode_return)
    np.testing.assert_allclose(returns["mjx"], returns["analytic"], rtol=1e-4)
    with pytest.raises(ValueError, match="backend='warp' is not known; allowed: analytic, mjx"):
        exp.balance_task("warp")
    with pytest.raises(ValueError, match="part\\(s\\) mt-swingup have no MJX twin"):
        exp.run_parts(ExperimentArgs(quick=True, backend="mjx"), ("mt-swingup", "mt-balance2"))
    experiments = load_all()
    assert experiments.get("mt-balance2").backends == ("analytic", "mjx")
    assert experiments.get("mt-swingup").backends == ("analytic",)
