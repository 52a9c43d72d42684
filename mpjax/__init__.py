"""mpjax: batched, jitted movement-skill learning in JAX.

Pure functions over explicit pytrees, written for one instance and batched with
``jax.vmap``: task dynamics (:mod:`mpjax.dynamics`), the episodic rollout engine
(:mod:`mpjax.rollout`: plain and stateful policies), movement primitives, planners,
regressors and learners. The seeds' tasks live in the ``tasks`` package (``tasks.registry``);
the library never imports it.
"""

from mpjax import policies, rollout, types
from mpjax.rollout import (
    StatefulPolicy,
    compile_rollout,
    episode_keys,
    rollout_batch,
    rollout_population,
    summarize,
)

__version__ = "0.1.0"

__all__ = [
    "StatefulPolicy",
    "compile_rollout",
    "episode_keys",
    "policies",
    "rollout",
    "rollout_batch",
    "rollout_population",
    "summarize",
    "types",
]
