"""pmp-balance4's backends (tasks/experiments/pmp_balance4.py): which task, which planner model.

The learners themselves are too slow for the suite (the study is a script-sized run); the MJX
planner model's agreement with the analytic one is tests/test_sim.py's float64 cross-check."""

from __future__ import annotations

import pytest

from mpjax import sim
from tasks.experiments import load_all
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
