"""The ``aico`` benchmark's peer: crocoddyl/pinocchio integrate mpjax's 4-link model and cost."""

from __future__ import annotations

import numpy as np
import pytest

from tests.conftest import float64

crocoddyl = pytest.importorskip("crocoddyl")
pin = pytest.importorskip("pinocchio")

from benchmarks import aico as bench  # noqa: E402


@pytest.fixture(scope="module")
def problem():
    with float64():
        yield bench.Problem(horizon=100, dtype="float64")


def test_pinocchio_and_crocoddyl_dynamics_match_nlink(problem):
    """ABA, crocoddyl's forward dynamics and its RK4 step equal nlink's to float64 precision."""
    with float64():
        err = bench.check_peer_dynamics(problem, samples=50, seed=1)
    assert max(err.values()) < 1e-10, err


def test_crocoddyl_cost_matches_ours_on_a_rollout(problem):
    """The weight conventions (½‖·‖²_W, × dt, 1/dt at the phase ends, limits) match our cost."""
    with float64():
        g1 = np.asarray(problem.via_states(1)[0])
        croc = bench.CrocoddylProblem(problem, g1)
        rng = np.random.default_rng(0)
        limit = np.asarray(problem.task.params.chain.torque_limit)
        us = rng.uniform(-1.2, 1.2, (problem.horizon, limit.shape[0])) * limit  # some beyond the limits
        xs = np.array(croc.problem.rollout(list(us)))
        ours = problem.cost_of(problem.via_states(1)[0], xs, us)
    theirs = croc.problem.calc(list(xs), list(us))
    # crocoddyl integrates the running cost by RK4 quadrature over each step, we sample it at x_t
    assert theirs == pytest.approx(ours, rel=0.03)
