"""Registered benchmarks (host side); importing this package registers them all."""

import benchmarks.lawer
import benchmarks.pmp_generation  # noqa: F401
from benchmarks import (  # noqa: F401
    aico,
    asg,
    cgb,
    cmaes,
    dmp,
    grasp,
    mjx_rollout,
    mt_fqi,
    regression,
    rollout,
    scaling,
    synergies,
    vip,
)
