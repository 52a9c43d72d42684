"""Host side of mpjax: the only place besides ``mpjax.cli`` that prints, plots or writes.

``runloop`` (learner iteration with progress, JSONL, orbax checkpoints, resume),
``bench`` (benchmark harness and BENCHMARKS.md), ``report`` (reproduction output contract),
``study`` (the demo's rollout study), ``render`` (offscreen MuJoCo frames, GIF/MP4, HTML views).
"""

import importlib
from typing import Any

__all__ = ["bench", "claims", "jsonio", "render", "report", "runloop", "study"]


def __getattr__(name: str) -> Any:
    # the host modules import orbax, matplotlib and rich: loaded on first use, not with the package
    if name in __all__:
        return importlib.import_module(f"mpjax.host.{name}")
    raise AttributeError(f"module 'mpjax.host' has no attribute {name!r}")
