"""Validation helpers shared across mpjax (DESIGN.md rule 8).

Every check raises ``ValueError`` naming the argument, its value and what is allowed. The
``name`` is what the message shows, so a caller passes the qualified name a user knows,
e.g. ``check_int("cmaes.Config.popsize", value, 2)`` gives
``cmaes.Config.popsize=1 must be an integer ≥ 2``.

Checks of array values run only where the value is concrete: a traced value (inside
``jit``/``vmap``) cannot be inspected and is passed through unchecked (:func:`concrete`).
"""

from __future__ import annotations

import math
from typing import Any

import jax
import numpy as np


def check_choice(name: str, value: Any, allowed: tuple) -> None:
    """``ValueError`` naming ``name`` unless ``value`` is one of ``allowed``."""
    if value not in allowed:
        raise ValueError(f"{name}={value!r} is not known; allowed: {', '.join(map(str, allowed))}")


def check_int(name: str, value: Any, minimum: int, maximum: int | None = None) -> None:
    """``ValueError`` unless ``value`` is a Python/NumPy integer (not a bool) ≥ ``minimum``
    (and ≤ ``maximum`` when given)."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < minimum:
        allowed = f"≥ {minimum}" if maximum is None else f"in [{minimum}, {maximum}]"
        raise ValueError(f"{name}={value!r} must be an integer {allowed}")
    if maximum is not None and value > maximum:
        raise ValueError(f"{name}={value!r} must be an integer in [{minimum}, {maximum}]")


def check_bool(name: str, value: Any) -> None:
    """``ValueError`` unless ``value`` is ``True`` or ``False``."""
    if not isinstance(value, bool | np.bool_):
        raise ValueError(f"{name}={value!r} must be True or False")


def check_float(name: str, value: Any, low: float, high: float = math.inf, *, low_open: bool = True) -> None:
    """``ValueError`` unless ``value`` is a finite Python/NumPy number in (low, high]
    ([low, high] with ``low_open=False``)."""
    ok = isinstance(value, int | float | np.integer | np.floating) and not isinstance(value, bool)
    ok = ok and math.isfinite(value) and (value > low if low_open else value >= low) and value <= high
    if not ok:
        bracket = "(" if low_open else "["
        raise ValueError(f"{name}={value!r} must be a finite number in {bracket}{low}, {high}]")


def concrete(value: Any) -> np.ndarray | None:
    """``value`` as a float64 NumPy array, or None when it is traced."""
    if isinstance(value, jax.core.Tracer):
        return None
    return np.asarray(value, dtype=np.float64)


def check_positive(name: str, value: Any) -> None:
    """``ValueError`` for a concrete value that is not positive and finite everywhere."""
    v = concrete(value)
    if v is not None and not (np.all(np.isfinite(v)) and np.all(v > 0)):
        raise ValueError(f"{name}={v.tolist()!r} must be positive and finite")


def check_nonnegative(name: str, value: Any) -> None:
    """``ValueError`` for a concrete value that is not finite and ≥ 0 everywhere."""
    v = concrete(value)
    if v is not None and not (np.all(np.isfinite(v)) and np.all(v >= 0)):
        raise ValueError(f"{name}={v.tolist()!r} must be finite and ≥ 0")


def check_interval(name: str, value: Any, low: float, high: float, *, low_open: bool = True) -> None:
    """``ValueError`` for a concrete value outside (low, high] ([low, high] with ``low_open=False``)."""
    v = concrete(value)
    if v is None:
        return
    ok = np.all(v > low) if low_open else np.all(v >= low)
    if not (np.all(np.isfinite(v)) and ok and np.all(v <= high)):
        bracket = "(" if low_open else "["
        raise ValueError(f"{name}={v.tolist()!r} must lie in {bracket}{low}, {high}]")
