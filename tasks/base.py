"""What the analytic tasks of ``tasks/`` share beyond the library's task base.

The task base itself -- :class:`~mpjax.task.TaskState`, :class:`~mpjax.task.TaskConfig`,
:class:`~mpjax.task.AnalyticTask`, :class:`~mpjax.task.TaskEntry`,
:func:`~mpjax.task.build_task`, :func:`~mpjax.task.resolve_dtype` -- lives in the library,
:mod:`mpjax.task` (the MJX tasks of :mod:`mpjax.sim` use it too). This module adds the
swing-up tasks' shared config and params, and angle wrapping.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from mpjax._checks import check_choice
from mpjax._struct import config_dataclass, pytree_dataclass
from mpjax.task import TaskConfig


def wrap_angle(a: jax.Array) -> jax.Array:
    """Map angles to [−π, π)."""
    return (a + jnp.pi) % (2 * jnp.pi) - jnp.pi


@config_dataclass
class SwingupConfig(TaskConfig):
    """Config of the swing-up tasks: ``start`` is ``"bottom"`` or ``"random"`` (the random-start
    episodes of the thesis' data collection)."""

    start: str = "bottom"

    def validate(self) -> None:
        super().validate()
        check_choice("start", self.start, ("bottom", "random"))


@pytree_dataclass
class SwingupParams:
    """Params of the swing-up tasks: the dynamics model, the quadratic reward weights
    r = −c₁·distance² − c₂·u² and the torque bounds (A,)."""

    model: Any
    c1: jax.Array
    c2: jax.Array
    action_low: jax.Array
    action_high: jax.Array


def swingup_params(model: Any, dtype, max_torque: float, c1: float, c2: float) -> SwingupParams:
    return SwingupParams(
        model=model,
        c1=jnp.asarray(c1, dtype),
        c2=jnp.asarray(c2, dtype),
        action_low=jnp.full((1,), -max_torque, dtype),
        action_high=jnp.full((1,), max_torque, dtype),
    )


def lqr_gain(task: Any, state_weight: tuple, torque_weight: tuple) -> np.ndarray:
    """(n, 2n) the continuous-time LQR gain K of ``task``'s linearisation at x = 0, u = 0
    (Q = diag(state_weight), R = diag(torque_weight); u = −K x), from its ``derivative(x, u)``."""
    import scipy.linalg

    n = len(torque_weight)
    x0, u0 = jnp.zeros(2 * n), jnp.zeros(n)
    a = np.asarray(jax.jacobian(task.derivative, 0)(x0, u0), np.float64)
    b = np.asarray(jax.jacobian(task.derivative, 1)(x0, u0), np.float64)
    p = scipy.linalg.solve_continuous_are(a, b, np.diag(state_weight), np.diag(torque_weight))
    return np.linalg.solve(np.diag(torque_weight), b.T @ p)
