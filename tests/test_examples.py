"""The gallery (``examples/``): every script runs in its ``--quick`` form, writes a non-blank
figure and prints sensible numbers.

The scripts run in this process (``main(["--quick", "--out", ...])``: one JAX import for all,
and the suite's strict numerics apply to them too).
"""

from __future__ import annotations

import importlib
import math
import sys
from pathlib import Path

import matplotlib.image
import numpy as np
import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
GALLERY = ("dmp_imitation", "aico_torque_limits", "cma_1024_runs", "lwr_model", "cgb_decision", "pmp_learning")


def run(name: str, tmp_path: Path) -> tuple[dict[str, float], Path]:
    if str(EXAMPLES) not in sys.path:
        sys.path.insert(0, str(EXAMPLES))  # as `python examples/NAME.py` has it (the scripts import _gallery)
    module = importlib.import_module(name)
    out = tmp_path / f"{name}.png"
    result = module.main(["--quick", "--out", str(out)])
    image = matplotlib.image.imread(out)
    assert image.ndim == 3 and image.shape[0] > 100 and image.shape[1] > 100
    assert float(np.ptp(image[..., :3])) > 0.5, f"{out} is blank"
    assert all(math.isfinite(v) for v in result.values()), result
    return result, out


def test_every_example_is_tested_and_has_its_committed_figure():
    scripts = {p.stem for p in EXAMPLES.glob("*.py") if not p.stem.startswith("_")}
    assert scripts == {*GALLERY, "mjcf_cartpole_dmp"}
    for name in scripts:
        figure = EXAMPLES / "figures" / f"{name}.png"
        assert figure.is_file() and figure.stat().st_size <= 150_000, figure


def test_dmp_imitation(tmp_path):
    r, _ = run("dmp_imitation", tmp_path)
    assert r["imitation_rel_error"] < 0.01 and r["goal_error_max"] < 0.01 and r["slow_end_error"] < 0.01


def test_aico_torque_limits(tmp_path):
    r, _ = run("aico_torque_limits", tmp_path)
    assert r["free_peak_torque"] > r["u_max"]  # the limit binds
    assert r["limited_peak_torque"] <= 1.02 * r["u_max"]  # switched penalty: violations ~1/w_u


def test_cma_1024_runs(tmp_path):
    r, _ = run("cma_1024_runs", tmp_path)
    assert r["runs"] == 64 and 0.0 <= r["solved_fraction"] <= 1.0 and r["median_final"] < 100.0


def test_lwr_model(tmp_path):
    r, _ = run("lwr_model", tmp_path)
    assert r["rms_error"] < 0.5 * r["noise_std"] and r["slope_rms_error"] < 3.0


def test_cgb_decision(tmp_path):
    r, _ = run("cgb_decision", tmp_path)
    assert 0.0 <= r["last_action"] <= 1.0 and 0.0 < r["last_exploitation"] <= 1.0 + 1e-6
    assert r["mean_reward_last5"] > 0.5  # on one of the two peaks


def test_pmp_learning(tmp_path):
    r, _ = run("pmp_learning", tmp_path)
    assert r["best_cost"] <= r["first_cost"] and 0.0 < r["via_time"] < 0.5


@pytest.mark.slow
def test_mjcf_cartpole_dmp(tmp_path):
    r, _ = run("mjcf_cartpole_dmp", tmp_path)
    assert r["final_best_return"] >= r["first_best_return"] and 0.0 <= r["upright_fraction"] <= 1.0
