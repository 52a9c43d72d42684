"""Partial reads of the Ch. 8 learners' runs (``mpjax reproduce pmp-balance4 --partial``)."""

import jax.numpy as jnp
import pytest

from mpjax.host import runloop
from tasks.experiments import _ch8
from tasks.experiments import pmp_balance4 as pb4

TRIALS = 3


def step(carry, keys):
    """A stand-in generation: every trial's cost falls by one."""
    del keys
    carry = carry - 1.0
    metrics = {"best_f": carry, "mean_f": carry + 0.5, "evaluations": jnp.full((TRIALS,), 4.0), "nonfinite": carry * 0}
    return carry, metrics


def test_read_trials_returns_the_finished_generations_while_the_run_is_held(tmp_path):
    run_dir = tmp_path / "run"
    carry0 = jnp.zeros(TRIALS)
    assert _ch8.read_trials(step, carry0, TRIALS, 10, 0, run_dir, {"x": 1}, chunk=1) is None  # not started
    # an interrupted learner: 5 of its generations done (its checkpoint at 5), the folder still held
    state, curve = _ch8.run_trials(step, carry0, TRIALS, 5, 0, run_dir, {"x": 1}, chunk=1)
    with runloop.RunLock(run_dir):
        read = _ch8.read_trials(step, carry0, TRIALS, 10, 0, run_dir, {"x": 1}, chunk=1)
    assert read is not None
    state_read, partial = read
    assert partial["generations"] == 10 and partial["generations_done"] == 5
    assert jnp.array_equal(state_read, state) and (partial["best"] == curve["best"]).all()
    assert partial["best"][-1].tolist() == [-5.0] * TRIALS
    assert not (run_dir / "checkpoints" / "10").exists()  # nothing learned


def test_every_pmp_balance4_claim_names_its_learners():
    assert set(pb4.CLAIM_LEARNERS) == {c.id for c in pb4.CLAIMS}
    assert {k for v in pb4.CLAIM_LEARNERS.values() for k in v} <= set(pb4.LEARNERS)
    curves = {"PMP-CMA": {"generations": 4, "generations_done": 4}, "LWR": {"generations": 4, "generations_done": 1}}
    assert pb4._unfinished(curves | {"DMP-PI2": None}) == {"LWR": "1 of 4 generations", "DMP-PI2": "not started"}


def test_learn_learner_names_the_allowed_learners():
    with pytest.raises(ValueError, match="learner='PMP' is not known; allowed: DMP-CMA, DMP-PI2, PMP-CMA"):
        pb4.learn_learner("PMP", None, None, 2, 30, 0, True, "tag")
