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
import warnings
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


def real_array(name: str, value: Any) -> jax.Array:
    """``value`` as a JAX array of real numbers (bool, integer or float), or ``ValueError`` (a
    string, None, a ragged list or a complex array is no such array)."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)  # NumPy on a list of strings
            array = jax.numpy.asarray(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}={value!r:.80} must be an array of real numbers") from None
    if array.dtype.kind not in "biuf":
        raise ValueError(f"{name} has dtype {array.dtype}; allowed: real numbers (bool, integer, float)")
    return array


def host_real_array(name: str, value: Any) -> np.ndarray:
    """``value`` as a float64 NumPy array (a setting read on the host, never traced), or
    ``ValueError`` naming ``name`` for what is no array of real numbers."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            array = np.asarray(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}={value!r:.80} must be an array of real numbers") from None
    if array.dtype.kind not in "biuf":
        raise ValueError(f"{name}={value!r:.80} has dtype {array.dtype}; allowed: real numbers")
    return array.astype(np.float64)


def real_scalar_or_array(name: str, value: Any, dtype: Any) -> jax.Array:
    """``value`` cast to ``dtype`` (a float dtype), or ``ValueError`` naming ``name`` for what is no
    array of real numbers or overflows the dtype (1e39 to float32)."""
    if isinstance(value, jax.core.Tracer):
        return real_array(name, value).astype(dtype)
    host = host_real_array(name, value)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # the overflow is the error below
        cast = host.astype(jax.numpy.dtype(dtype))
    if np.any(np.isfinite(host) & ~np.isfinite(cast)):
        raise ValueError(f"{name}={value!r:.80} overflows {jax.numpy.dtype(dtype).name}")
    return jax.numpy.asarray(cast)


def check_finite(name: str, value: Any) -> None:
    """``ValueError`` for a concrete value with a NaN or ±inf entry."""
    v = concrete(value)
    if v is not None and not np.all(np.isfinite(v)):
        bad = np.flatnonzero(~np.isfinite(v.ravel()))
        raise ValueError(
            f"{name} has {bad.size} non-finite entries (first at flat index {int(bad[0])}); must be finite"
        )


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
