"""The ``vip`` reproduction (tasks/experiments/vip.py): a smoke run of the cannon part, resumable; the
balancing problem and one balancing learner."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mpjax.host import report
from tasks.experiments import ExperimentArgs, load_all
from tasks.experiments import _vip_balance as balance
from tasks.experiments import vip as exp


def test_registered():
    names = load_all().names()
    assert "vip" in names and all(f"vip-{p}" in names for p in exp.PARTS)


def test_smoke_cannon_writes_results_with_claims_and_resumes(tmp_path, monkeypatch):
    monkeypatch.setattr(exp, "RUNS", tmp_path / "runs")
    rep = exp.run_parts(ExperimentArgs(quick=True, seed=0), ("cannon",), mode=exp.SMOKE)
    folder, _ = report.write(rep, tmp_path / "out", wall_time_s=1.0)
    res = json.loads((folder / "results.json").read_text())
    assert {c["id"] for c in res["claims"]} == {
        "fig10.3-i-final",
        "fig10.3-m-final",
        "fig10.3-i-better",
        "fig10.3-crkr-as-fast-as-m",
        "fig10.3-crkr-worse",
        "fig10.3-fd-episodes",
    }
    assert (folder / "vip_cannon.png").exists()
    curves = res["data"]["cannon"]["median_miss"]
    assert len(curves["I"]) == exp.SMOKE.episodes // exp.EVAL_EVERY
    assert all(np.isfinite(curves["I"])) and all(np.isfinite(curves["M"]))
    # resumable: a second call finds every chunk checkpointed and recomputes nothing
    again = exp.learn_cannon(exp.SMOKE, "I", 0)
    assert again[:, -1].tolist() == pytest.approx(res["data"]["cannon"]["trial_final_miss"]["I"])


def test_unknown_part_raises():
    with pytest.raises(ValueError, match="sub-experiment"):
        exp.run_parts(ExperimentArgs(quick=True), ("balance",))


# ---------------------------------------------------------------------------------------------
# the balancing parts (tasks/experiments/_vip_balance.py): the problem and one learner, resumable


@pytest.fixture(scope="module")
def balance_problem():
    return balance.balance_problem(0.0, 25.0, horizon=200)


def test_balance_problem_costs_and_errors(balance_problem):
    import jax
    import jax.numpy as jnp

    p = balance_problem
    low, high = balance.template_box(2)
    assert p.param_dim == low.size == high.size == 21  # m1 12 + m2 9 (the thesis' appendix count)
    assert np.all(low < high)
    w = jax.random.uniform(jax.random.PRNGKey(0), (3, 21))
    # one force, two ways: the learner's batched costs and the evaluation's cost_at agree
    fixed = balance.with_push(p, 20.0, 20.0)
    batched = np.asarray(jax.jit(fixed.costs)(jax.random.PRNGKey(1), w))
    single = np.asarray(jax.jit(jax.vmap(lambda x: balance.cost_at(p, jnp.float32(20.0), x)))(w))
    np.testing.assert_allclose(batched, single, rtol=1e-5)
    assert np.all(np.isfinite(batched)) and np.all(batched > 0)
    # a cost of falls only: fall_time inverts −2000 (T − 5)²
    assert balance.fall_time(2000.0 * 4.0**2) == pytest.approx(1.0)
    assert balance.fall_time(0.0) == pytest.approx(5.0)
    with pytest.raises(ValueError, match="push_low"):
        balance.balance_problem(10.0, 5.0)


def test_balance_learner_runs_and_resumes(balance_problem, tmp_path):
    mode = balance.BALANCE_MODES["smoke"]
    pushes = (np.full(2, 20.0, np.float32), np.full(2, 20.0, np.float32))
    forces = np.full((2, 1), 20.0, np.float32)
    out = balance._learn_vip(balance_problem, mode, pushes, forces, "I", False, 0, tmp_path / "vip")
    assert out["eval"].shape == (2, mode.chunks, 2) and np.all(np.isfinite(out["eval"]))
    reward, balanced = out["eval"][..., 0], out["eval"][..., 1]
    assert np.all(reward < 0) and np.all((balanced >= 0) & (balanced <= 1)) and np.all(np.isfinite(out["samples"]))
    again = balance._learn_vip(balance_problem, mode, pushes, forces, "I", False, 0, tmp_path / "vip")
    np.testing.assert_array_equal(again["eval"], out["eval"])  # every chunk checkpointed: nothing recomputed


def test_balance_problem_on_the_mjx_twin_costs_what_the_analytic_one_does(balance_problem):
    """``--backend mjx``: the same problem on ``balance-2link-mjx`` (MJX integrates the same
    equations, MJX applies the push): the costs of a few random templates agree."""
    import jax

    from mpjax import sim

    twin = balance.balance_problem(0.0, 25.0, horizon=200, backend="mjx")
    assert isinstance(twin.task, sim.MirrorTask) and twin.param_dim == balance_problem.param_dim
    w = jax.random.uniform(jax.random.PRNGKey(0), (3, 21))
    key = jax.random.PRNGKey(1)  # the same pushes on both
    np.testing.assert_allclose(
        np.asarray(jax.jit(twin.costs)(key, w)), np.asarray(jax.jit(balance_problem.costs)(key, w)), rtol=1e-4
    )
    with pytest.raises(ValueError, match="backend='warp' is not known; allowed: analytic, mjx"):
        balance.balance_task_name(2, "warp")
    with pytest.raises(ValueError, match="part\\(s\\) toy, cannon have no MJX twin"):
        exp.run_parts(ExperimentArgs(quick=True, backend="mjx"), ("toy", "cannon", "balance2"))
    experiments = load_all()
    assert experiments.get("vip-balance2").backends == ("analytic", "mjx")
    assert experiments.get("vip-cannon").backends == ("analytic",)
