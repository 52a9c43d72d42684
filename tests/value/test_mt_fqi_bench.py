"""The ``mt-fqi`` benchmark's NumPy/scikit-learn reference computes ``mt_fqi.fit`` (float64, a tiny size)."""

from __future__ import annotations

import pytest

from benchmarks import mt_fqi as bench


@pytest.mark.parametrize("kernel", ["gauss", "tree"])
def test_reference_equals_mt_fqi_fit(kernel):
    # two FQI iterations (the bootstrap from a non-zero V, the warm start), two re-estimations an
    # iteration; fewer trees than the benchmark's 80 to stay fast
    c = bench.compare(kernel, decisions=36, n_fqi=2, n_opt=4, m_opt=2, n_trees=8, own=False)
    worst = max(c["diff"][k] for k in bench.MODEL_KEYS)
    # the benchmark's own bands hold at XLA's default flags; the suite's loop emitters
    # (tests/conftest.py) sum in another order, which the step rule amplifies: u differed by
    # 1.6e-9 from the peer there (1e-9 is the Gaussian band), so the suite allows 10x
    tolerance = bench.CHECK_TOLERANCE_TREE if kernel == "tree" else 10 * bench.CHECK_TOLERANCE
    assert worst <= tolerance, c["diff"]
    if kernel == "tree":  # the oracle replaced the peer's own refit targets by ours: equal to rounding
        assert c["refit_target_diff"] < 1e-9
