"""The grasp-pose chart of CGB's pose mode: (position, orientation) ↔ action (p, ω) ∈ ℝ⁶.

Kroemer, Detry, Piater, Peters (2010) (spec grasping_cgb_reactive §2.1, §8.1 [P]): a grasp is
(p, ω) ∈ ℝ⁶ with p the position and ω = log(R_refᵀR) the rotation vector of the hand
orientation R around a reference R_ref (:func:`pose_to_action`, :func:`action_to_pose`,
:func:`pose_bounds`); :mod:`mpjax.grasping.cgb` learns over these actions with a kernel that is
Euclidean in ℝ⁶ with separate widths.

Notation:
  p ∈ ℝ³         hand position in the object frame (metres)
  R, R_ref       hand and reference orientations (3 × 3 rotation matrices)
  ω ∈ ℝ³         rotation vector, θ = ‖ω‖;  [ω]× its skew-symmetric (hat) matrix
  exp([ω]×)      I + (sin θ / θ) [ω]× + ((1 − cos θ) / θ²) [ω]×²   (Rodrigues; series near θ = 0)
  q = (w, v)     the unit quaternion of R_refᵀR (w scalar, v ∈ ℝ³), ω = 2 atan2(‖v‖, w) v / ‖v‖

**Chosen** (the texts are silent): ω from the sign-canonicalised quaternion (w ≥ 0) of R_refᵀR,
so ‖ω‖ ≤ π; the default rotation box [−π/2, π/2]³ keeps ‖ω‖ ≤ √3 π/2 < π, where the chart is
one-to-one.

References: O. Kroemer, R. Detry, J. Piater, J. Peters, "Combining active learning and reactive
control for robot grasping", Robotics and Autonomous Systems 58 (2010) 1105–1116 (spec
grasping_cgb_reactive §2.1, §8.1.4, §8.1.5); S. W. Shepperd, "Quaternion from rotation matrix",
Journal of Guidance and Control 1(3) (1978) 223–224 (the quaternion of a rotation matrix).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import numpy.typing as npt
from jax.typing import ArrayLike

__all__ = ["action_to_pose", "pose_bounds", "pose_to_action"]

_HIGHEST = jax.lax.Precision.HIGHEST


def _hat(w):
    z = jnp.zeros_like(w[..., 0])
    return jnp.stack(
        [
            jnp.stack([z, -w[..., 2], w[..., 1]], -1),
            jnp.stack([w[..., 2], z, -w[..., 0]], -1),
            jnp.stack([-w[..., 1], w[..., 0], z], -1),
        ],
        -2,
    )


def _exp_so3(w):
    """Rodrigues: exp([ω]×) for ω (3,), with the series near θ = 0."""
    theta2 = jnp.dot(w, w)
    small = theta2 < 1e-8
    t2 = jnp.where(small, 1.0, theta2)
    t = jnp.sqrt(t2)
    a = jnp.where(small, 1.0 - theta2 / 6.0, jnp.sin(t) / t)
    b = jnp.where(small, 0.5 - theta2 / 24.0, (1.0 - jnp.cos(t)) / t2)
    k = _hat(w)
    return jnp.eye(3, dtype=w.dtype) + a * k + b * jnp.matmul(k, k, precision=_HIGHEST)


def _quaternion(r):
    """(w, x, y, z) of a rotation matrix, Shepperd's method without branches, w ≥ 0."""
    r00, r11, r22 = r[0, 0], r[1, 1], r[2, 2]
    tr = r00 + r11 + r22
    cands = jnp.stack(
        [
            jnp.stack([1.0 + tr, r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]]),
            jnp.stack([r[2, 1] - r[1, 2], 1.0 + r00 - r11 - r22, r[0, 1] + r[1, 0], r[0, 2] + r[2, 0]]),
            jnp.stack([r[0, 2] - r[2, 0], r[0, 1] + r[1, 0], 1.0 - r00 + r11 - r22, r[1, 2] + r[2, 1]]),
            jnp.stack([r[1, 0] - r[0, 1], r[0, 2] + r[2, 0], r[1, 2] + r[2, 1], 1.0 - r00 - r11 + r22]),
        ]
    )
    pivot = jnp.stack([tr, r00, r11, r22])
    i = jnp.argmax(pivot)
    q = cands[i]
    q = q / jnp.linalg.norm(q)
    return jnp.where(q[0] < 0, -q, q)  # canonical sign (spec §2.1)


def _log_so3(r):
    """ω = log(R) with ‖ω‖ ≤ π, from the canonical quaternion (robust near 0 and π)."""
    q = _quaternion(r)
    w, v = q[0], q[1:]
    s = jnp.linalg.norm(v)
    small = s < 1e-6
    s_safe = jnp.where(small, 1.0, s)
    factor = jnp.where(
        small,
        2.0 / jnp.maximum(w, 1e-30) * (1.0 - jnp.square(s) / (3.0 * jnp.square(w))),
        2.0 * jnp.arctan2(s_safe, w) / s_safe,
    )
    return factor * v


def pose_to_action(position: ArrayLike, rotation: ArrayLike, reference: ArrayLike) -> jax.Array:
    """Grasp pose → action (p, ω), ω = log(R_refᵀ R) (spec §2.1 [P]).

    Args:
      position: (3,) hand position p in the object frame (metres).
      rotation: (3, 3) hand orientation R in the object frame.
      reference: (3, 3) reference orientation R_ref (e.g. the mean demonstrated orientation).

    Returns:
      (6,) [p, ω] with ‖ω‖ ≤ π.
    """
    position, rotation, reference = jnp.asarray(position), jnp.asarray(rotation), jnp.asarray(reference)
    if position.shape != (3,) or rotation.shape != (3, 3) or reference.shape != (3, 3):
        raise ValueError(
            f"position, rotation, reference have shapes {position.shape}, {rotation.shape}, "
            f"{reference.shape}; allowed: (3,), (3, 3), (3, 3)"
        )
    rel = jnp.matmul(reference.T, rotation, precision=_HIGHEST)
    return jnp.concatenate([position, _log_so3(rel).astype(position.dtype)])


def action_to_pose(action: ArrayLike, reference: ArrayLike) -> tuple[jax.Array, jax.Array]:
    """Action (p, ω) → grasp pose (p, R_ref exp([ω]×)) (spec §2.1 [P]).

    Args:
      action: (6,) [p, ω].
      reference: (3, 3) R_ref.

    Returns:
      (position (3,), rotation (3, 3)).
    """
    action, reference = jnp.asarray(action), jnp.asarray(reference)
    if action.shape != (6,) or reference.shape != (3, 3):
        raise ValueError(f"action, reference have shapes {action.shape}, {reference.shape}; allowed: (6,), (3, 3)")
    return action[:3], jnp.matmul(reference, _exp_so3(action[3:]), precision=_HIGHEST)


def pose_bounds(
    position_low: npt.ArrayLike, position_high: npt.ArrayLike, max_angle: float = math.pi / 2
) -> tuple[np.ndarray, np.ndarray]:
    """The 6-D action box of grasp poses: a position box and |ω_i| ≤ max_angle (spec §8.1.5).

    Args:
      position_low, position_high: (3,) the position box (e.g. the object's bounding box
        inflated by 5 cm, spec §8.1.5).
      max_angle: bound of each rotation-vector component, 0 < max_angle ≤ π/√3 (so that
        ‖ω‖ ≤ π on the whole box and the chart stays one-to-one); default π/2.

    Returns:
      (low (6,), high (6,)) NumPy float64 arrays for :func:`mpjax.grasping.cgb.default_params`.
    """
    lo, hi = np.asarray(position_low, np.float64), np.asarray(position_high, np.float64)
    if lo.shape != (3,) or hi.shape != (3,) or not np.all(lo < hi):
        raise ValueError(f"position_low={lo!r}, position_high={hi!r} must be (3,) with low < high")
    a = float(max_angle)
    if not (0 < a <= math.pi / math.sqrt(3)):
        raise ValueError(f"max_angle={max_angle!r} must be in (0, π/√3 ≈ 1.814]")
    return np.concatenate([lo, np.full(3, -a)]), np.concatenate([hi, np.full(3, a)])
