"""Registered benchmarks (host side); importing this package registers them all."""

import mpjax.benchmarks.lawer
import mpjax.benchmarks.pmp_generation  # noqa: F401
from mpjax.benchmarks import aico, cgb, cmaes, dmp, mjx_rollout, regression, rollout  # noqa: F401
