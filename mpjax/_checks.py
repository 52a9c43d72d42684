"""Validation helpers shared across mpjax (``ValueError`` naming the argument, its value and
what is allowed)."""

from __future__ import annotations

from typing import Any


def check_choice(name: str, value: Any, allowed: tuple) -> None:
    """``ValueError`` naming ``name`` unless ``value`` is one of ``allowed``."""
    if value not in allowed:
        raise ValueError(f"{name}={value!r} is not known; allowed: {', '.join(map(str, allowed))}")
