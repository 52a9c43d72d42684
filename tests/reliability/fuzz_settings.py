"""The hypothesis settings the suite's fuzz tests share (``scripts/fuzz.py`` seeds its own runs)."""

from __future__ import annotations

from hypothesis import HealthCheck, settings


def suite_settings(max_examples: int) -> settings:
    """``max_examples`` derandomised cases: the same on every run, so CI time and failures are reproducible."""
    return settings(
        max_examples=max_examples,
        deadline=None,
        database=None,
        derandomize=True,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much, HealthCheck.data_too_large],
    )
