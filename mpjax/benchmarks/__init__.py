"""Registered benchmarks (host side); importing this package registers them all."""

from mpjax.benchmarks import dmp, mjx_rollout, rollout  # noqa: F401
