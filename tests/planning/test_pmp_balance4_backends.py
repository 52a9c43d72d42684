"""pmp-balance4's backends (tasks/experiments/pmp_balance4.py): which task, which planner model.

The learners themselves are too slow for the suite (the study is a script-sized run); the MJX
planner model's agreement with the analytic one is tests/test_sim.py's float64 cross-check."""

from __future__ import annotations

import pytest

from mpjax import sim
from tasks.experiments import load_all, twin_name
from tasks.experiments import pmp_balance4 as pb


def test_backends_pick_the_twin_and_its_linearisation():
    analytic, twin = pb.make_task("analytic"), pb.make_task("mjx", control_noise_std=0.0)
    assert not isinstance(analytic, sim.MirrorTask) and isinstance(twin, sim.MirrorTask)
    assert sim.analytic_task(analytic) is analytic and sim.analytic_task(twin) is twin.base
    assert float(sim.analytic_task(twin).params.control_noise_std) == 0.0  # overrides reach the twin's base
    assert pb.planner_linearization(analytic) is None and callable(pb.planner_linearization(twin))
    cfg, _, dynamics, problem, _ = pb.setup(twin)
    assert dynamics == twin.dynamics and cfg.n_steps == twin.spec.horizon and problem.x0.shape == (8,)
    assert load_all().get("pmp-balance4").backends == ("analytic", "mjx")
    with pytest.raises(ValueError, match="backend='warp' is not known; allowed: analytic, mjx"):
        pb.make_task("warp")


def test_twin_name_is_the_one_backend_check():
    """Every reproduction names its task on a backend through twin_name (pmp-balance4, vip's and
    mt-rl's balancers, lawer's settings): the twin when there is one, a clear error otherwise."""
    assert twin_name("balance-4link") == "balance-4link" and twin_name("balance-2link", "mjx") == "balance-2link-mjx"
    with pytest.raises(ValueError, match="task 'puddle-2d' has no such twin; allowed: analytic"):
        twin_name("puddle-2d", "mjx")


def test_model_reason_names_the_model_check_when_there_is_one():
    """Fig. 8.11's miss reason: with the model check (a θ known to balance, planned on the learned
    models) it blames the models with its numbers; without it, the buffers' statistics."""
    model = {"buffer_fill": 1e5, "buffer_torque_std": 59.2, "episodes": 2996.0}
    check = {"true_model_cost": 24.5, "learned_model_cost": [40000.0, 50000.0], "learned_model_fall_rate": [1.0, 1.0],
             "relative_error": [0.4, 0.5], "kernel_mass": [0.01, 0.03], "rollouts": 10}  # fmt: skip
    with_check = pb._model_reason({"fig8_9": {"PMP-CMA (LWR model)": model}, "model_check": check})
    assert with_check.startswith("the learned models, not the search: PMP-CMA's best θ costs 24 planned on the true")
    assert "45000 (falls 100 %)" in with_check and "relative error of 0.45 from a kernel mass of 0.02" in with_check
    without = pb._model_reason({"fig8_9": {"PMP-CMA (LWR model)": model}})
    assert without.startswith("the model's buffers hold 100000 transitions after 2996 episodes")
