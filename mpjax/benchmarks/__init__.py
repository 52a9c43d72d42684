"""Registered benchmarks (host side); importing this package registers them all."""

from mpjax.benchmarks import aico, cmaes, dmp, mjx_rollout, regression, rollout  # noqa: F401
