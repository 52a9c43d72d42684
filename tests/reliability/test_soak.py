"""scripts/soak.py's measurement: the memory criterion, the compile counter and the driver on a
tiny soak (the soaks themselves are long runs, results in results/reliability/soak.json)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

pytestmark = pytest.mark.reliability

_PATH = Path(__file__).resolve().parents[2] / "scripts" / "soak.py"
_spec = importlib.util.spec_from_file_location("soak_script", _PATH)
soak = importlib.util.module_from_spec(_spec)
sys.modules["soak_script"] = soak
_spec.loader.exec_module(soak)


def test_memory_fit_finds_a_leak_and_passes_a_flat_line():
    it = np.arange(1, 11) * 1000
    flat = soak.memory_fit(it, 500 + 0.3 * np.sin(it))
    assert flat["ok"] is True and flat["warmup_calls"] == 2 and abs(flat["drift_mb"]) < 1
    leak = soak.memory_fit(it, 500 + 0.005 * it)  # 5 MB per 1000 iterations
    assert leak["ok"] is False and leak["slope_mb_per_1000"] == pytest.approx(5.0)
    assert leak["drift_mb"] == pytest.approx(5.0 * 7)  # over the span after the warm-up (3000 .. 10000)
    assert soak.memory_fit([1000], [5.0])["ok"] is None  # one sample: no line
    with pytest.raises(ValueError, match="matching non-empty"):
        soak.memory_fit([1, 2], [1.0])


def test_sizes_give_at_least_four_whole_calls():
    assert soak.sizes("cmaes", 1.0) == (100, 1000)
    calls, per_call = soak.sizes("rollout", 0.001)  # 1000 episodes: 4 calls of 250
    assert calls >= soak.MIN_CALLS and calls * per_call >= 1000


def test_drive_counts_compiles_after_the_first_call_and_nan():
    state = {"n": 0}
    f = jax.jit(lambda x: jnp.log(x))

    def call(i):
        shape = (3,) if i < 2 else (4,)  # the third call changes the shape: one recompilation
        y = f(jnp.full(shape, -1.0 if i == 3 else 2.0))  # the fourth: log(-1) = NaN
        state["n"] += 1
        nan, inf = soak.nan_inf(y)
        return {"nan": nan, "inf": inf, "inf_flagged": 0}

    record = soak.drive(soak.Soak("cmaes", "a toy soak under a known name", 4, 10, call))
    assert state["n"] == 4 and record["iterations"] == 40
    assert record["compiles_first_call"] >= 1 and record["compiles_after_first_call"] >= 1
    assert record["nan"] == 4 and record["passed"]["no_nan"] is False and record["ok"] is False
    assert len(record["samples"]) == 4 and record["samples"][-1]["rss_mb"] > 0
