"""The ``synergies`` reproduction's pieces that need no robot: its references, programs, range and
limit readers, and its claims tables judged on made-up results (the runs themselves are the
reproduction's: ``mpjax reproduce synergies --quick``, 2.5 min on 2 CPU cores)."""

from __future__ import annotations

import numpy as np
import pytest

from mpjax.host.claims import evaluate
from tasks import hoap2
from tasks.experiments import ExperimentArgs, load_all
from tasks.experiments import synergies as E


def test_registered_parts_and_bad_part():
    names = load_all().names()
    assert "synergies" in names and all(f"synergies-{p}" in names for p in E.PARTS)
    with pytest.raises(ValueError, match="part 'e9' is not known"):
        E.run_parts(ExperimentArgs(quick=True), ("e9",))
    with pytest.raises(ValueError, match="engine='webots'"):
        E.run_parts(ExperimentArgs(quick=True), ("figs",), engine="webots")


def test_references_and_programs():
    n = E._steps(16.0)
    eight = E.figure_eight(n, factor=2.0)
    assert eight.shape == (n, 2)
    np.testing.assert_allclose(np.abs(eight).max(axis=0), [0.03, 0.06], rtol=1e-3)
    rect = E.rounded_rectangle(E._steps(13.0), size=1.0, period=12.0)
    half = 0.6 * np.asarray(hoap2.SP_HALF)
    np.testing.assert_allclose(np.abs(rect).max(axis=0), half, rtol=1e-3)
    assert np.all(np.abs(rect) <= half + 1e-12)
    q = hoap2.nominal_posture()
    prog = E.kick_program(q, E._steps(12.0))
    body, hip, knee = hoap2.joint_index(("body_joint_1", "rleg_joint_3", "rleg_joint_4"))
    t = np.arange(prog.shape[0]) * E.DT
    np.testing.assert_allclose(prog[t < 2], np.broadcast_to(q, prog[t < 2].shape))  # still until 2 s
    np.testing.assert_allclose(prog[t >= 11.5], np.broadcast_to(q, prog[t >= 11.5].shape), atol=1e-12)  # back
    assert prog[:, body].max() == pytest.approx(E.KICK[0]) and prog[:, hip].min() == pytest.approx(E.KICK[1])
    assert prog[:, knee].min() == pytest.approx(E.KICK[2])


def test_range_limit_and_decade_readers():
    f = np.round(np.arange(0.5, 2.51, 0.25), 3)
    ok = np.array([False, True, True, True, True, False, True, True, True])
    assert E._balanced_range(f, ok) == (0.75, 1.5)  # contiguous around 1: the island at 2.0–2.5 is not counted
    assert np.isnan(E._balanced_range(f, f != 1.0)[0])  # factor 1 itself fails: no range
    assert E._limit(np.array([0.4, 0.7, 1.0, 1.3]), np.array([True, True, False, True]), True) == 0.7
    assert E._limit(np.array([12.0, 6.0, 3.0]), np.array([True, True, False]), False) == 6.0
    assert E._decades(np.logspace(-2, 2, 5), np.array([False, True, True, True, False])) == pytest.approx(2.0)
    obs = np.zeros((2, 10, 6))
    obs[:, :, 5] = 0.01
    obs[1, 4:, 5] = 0.0
    np.testing.assert_allclose(E._margin_exit(obs, np.array([10, 10])), [np.inf, 4 * E.DT])


def test_claims_tables_judge_made_up_results():
    passing = {
        "e1": {
            "open_fail_median_s": 16.2,
            "open_failures_after_w2": True,
            "closed_fell": 0.0,
            "closed_exit": 0.0,
            "fail_fraction": {"open loop": 0.5, "closed loop": 0.0},
        },
        "e2": {
            "none_fall_s": 7.4,
            "ds_balanced": 1.0,
            "ss_balanced": 1.0,
            "rms_mm": {"DS-KS x": 5.0, "SS-KS x": 4.0, "DS-KS z": 1.0, "SS-KS z": 2.0},
        },
        "e3b": {"decades_kp": 2.2, "decades_kd": 1.8},
        "e4": {
            "size_diff_pct": 0.5,
            "speed_diff_pct": 0.8,
            "cost_ratio": 75.0,
            "limits": {"synergies": {"size": 1.0, "period_s": 2.0}, "online JPI": {"size": 1.0, "period_s": 2.0}},
            "cost_us": {"synergies": 1.0, "online JPI": 75.0, "ratio_batched": 70.0, "batch": 256, "ratio_flops": 60.0},
        },
    }
    for part, results in passing.items():
        claims = evaluate(E.CLAIMS[part], results)
        assert claims and all(c.passed for c in claims), (part, [c.id for c in claims if not c.passed])
    ranges = {
        f"{side} ({g[0]:g}, {g[1]:g})": E.E3A_PAPER[g][i] for g in E.E3A_GAINS for i, side in enumerate(("lo", "hi"))
    }
    e3a = dict(
        ranges,
        widths={"(20, 0)": 1.5, "(50, 0)": 0.6, "(80, 0.1)": 0.25},
        mse_at_1_mm2={"(20, 0)": 100.0, "(50, 0)": 50.0, "(80, 0.1)": 20.0},
    )
    assert all(c.passed for c in evaluate(E.CLAIMS["e3a"], e3a))
    e3a["lo (80, 0.1)"] = 0.5
    assert not next(c for c in evaluate(E.CLAIMS["e3a"], e3a) if c.id == "e3a-lo-80-0.1").passed
