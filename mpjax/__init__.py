"""mpjax: batched, jitted movement-skill learning in JAX.

Pure functions over explicit pytrees, written for one instance and batched with
``jax.vmap``: task dynamics (:mod:`mpjax.dynamics`), the episodic rollout engine
(:mod:`mpjax.rollout`: plain and stateful policies), movement primitives, planners,
regressors and learners. The seeds' tasks live in the ``tasks`` package (``tasks.registry``);
the library never imports it.
"""

from mpjax import params, policies, rollout, types
from mpjax.rollout import (
    CompiledRollout,
    StatefulPolicy,
    Transition,
    compile_rollout,
    episode_keys,
    rollout_batch,
    rollout_host,
    rollout_population,
    summarize,
)
from mpjax.types import Trajectory

__version__ = "0.1.0"

__all__ = [
    "CompiledRollout",
    "StatefulPolicy",
    "Trajectory",
    "Transition",
    "compile_rollout",
    "episode_keys",
    "params",
    "policies",
    "rollout",
    "rollout_batch",
    "rollout_host",
    "rollout_population",
    "summarize",
    "types",
]
