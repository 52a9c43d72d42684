"""The ``dmp`` benchmark's helpers (benchmarks/dmp.py): the roofline it divides by and the
problems it builds; nothing is timed or compiled."""

from __future__ import annotations

import pytest

from benchmarks import dmp as bench
from mpjax.primitives import dmp


@pytest.mark.parametrize(
    ("kind", "gbs"),
    [
        ("NVIDIA H100 80GB HBM3", 3350.0),  # SXM
        ("NVIDIA H100 PCIe", 2000.0),
        ("NVIDIA H100 NVL", 3900.0),
        ("NVIDIA H200", 4800.0),
        ("NVIDIA A100-SXM4-80GB", None),  # unknown: the benchmark falls back on its copy row
        ("cpu", None),
    ],
)
def test_peak_bandwidth_from_device_kind(kind, gbs):
    assert bench._peak_gbs(kind) == gbs


@pytest.mark.parametrize("shape", [bench.QUICK_THROUGHPUT, bench.THROUGHPUT])
def test_throughput_problem_is_valid_and_sized(shape):
    """τ = T Δt covers the grid in quick mode too, and the bytes counted are the arrays' own."""
    n, steps, dims, basis = (shape[k] for k in ("n", "steps", "dims", "basis"))
    config = bench._config(dims, basis, steps, "linear")
    weights, y0, goal = bench._problem(min(n, 8), dims, basis)
    params = bench._batched_params(config, weights, y0, goal)
    dmp.check_params(config, params, batched=True)
    assert bench._nbytes(params) == 4 * (weights.size + 3 * y0.size + dims + 1)
