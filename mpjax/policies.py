"""Simple reference policies with the rollout engine's signature.

``policy(params, observation (O,), t () int32, key) -> action (A,)``.

* :func:`constant` -- ``params`` is the action (A,); the zero policy is ``constant`` with
  zeros.
* :func:`uniform_random` -- ``params = (low (A,), high (A,))``; a_t ~ U[low, high].
* :func:`linear` -- ``params = (gain (A, O), offset (A,))``; a_t = gain · o_t + offset.

:data:`BUILTIN` maps the CLI's policy names to ``(policy, make_params(task))``.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp

from mpjax.types import Key, PyTree, Task

UNBOUNDED_RANGE = 1.0  # random actions of unbounded dimensions are drawn from ±this


def constant(params: jax.Array, obs: jax.Array, t: jax.Array, key: Key) -> jax.Array:
    """a_t = params (A,)."""
    return params


def uniform_random(params: tuple[jax.Array, jax.Array], obs: jax.Array, t: jax.Array, key: Key) -> jax.Array:
    """a_t ~ U[low, high] with ``params = (low (A,), high (A,))``."""
    low, high = params
    return jax.random.uniform(key, low.shape, low.dtype, low, high)


def linear(params: tuple[jax.Array, jax.Array], obs: jax.Array, t: jax.Array, key: Key) -> jax.Array:
    """a_t = K o_t + k with ``params = (K (A, O), k (A,))``."""
    gain, offset = params
    return gain @ obs + offset


def zero_params(task: Task) -> jax.Array:
    return jnp.zeros_like(task.action_low)


def uniform_params(task: Task, unbounded_range: float = UNBOUNDED_RANGE) -> tuple[jax.Array, jax.Array]:
    """The task's action bounds, with infinite ones replaced by ±``unbounded_range``."""
    low = jnp.where(jnp.isfinite(task.action_low), task.action_low, -unbounded_range)
    high = jnp.where(jnp.isfinite(task.action_high), task.action_high, unbounded_range)
    return low.astype(task.action_low.dtype), high.astype(task.action_low.dtype)


BUILTIN: dict[str, tuple[Callable, Callable[[Task], PyTree]]] = {
    "zero": (constant, zero_params),
    "random": (uniform_random, uniform_params),
}


def builtin(name: str, task: Task) -> tuple[Callable, PyTree]:
    """``(policy, params)`` of a built-in policy for ``task``; ValueError if unknown."""
    if name not in BUILTIN:
        raise ValueError(f"unknown policy {name!r}; valid policies: {', '.join(BUILTIN)}")
    policy, make = BUILTIN[name]
    return policy, make(task)
