"""The grasp-pose chart of mpjax.grasping.pose: round trips against SciPy, a one-to-one box, bad input."""

from __future__ import annotations

import math

import jax
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from mpjax.grasping import pose
from tests.conftest import float64


def test_pose_round_trip():
    with float64():
        rng = np.random.default_rng(0)
        rots = Rotation.random(20, random_state=1).as_matrix()
        ref = Rotation.random(random_state=2).as_matrix()
        special = [
            ref,
            ref @ Rotation.from_rotvec([1e-9, 0, 0]).as_matrix(),
            ref @ Rotation.from_rotvec([0, 0, math.pi - 1e-7]).as_matrix(),
        ]
        to_action = jax.jit(pose.pose_to_action)
        to_pose = jax.jit(pose.action_to_pose)
        for r in [*rots, *special]:
            p = rng.normal(size=3)
            a = to_action(p, r, ref)
            np.testing.assert_allclose(np.asarray(a[3:]), Rotation.from_matrix(ref.T @ r).as_rotvec(), atol=1e-6)
            p2, r2 = to_pose(a, ref)
            np.testing.assert_allclose(np.asarray(p2), p, atol=1e-12)
            np.testing.assert_allclose(np.asarray(r2), r, atol=1e-6)
        low, high = pose.pose_bounds(np.zeros(3), np.ones(3))
        for w in rng.uniform(low[3:], high[3:], (20, 3)):  # the chart is one-to-one on the box
            a = np.concatenate([np.zeros(3), w])
            np.testing.assert_allclose(np.asarray(to_action(*to_pose(a, ref), ref)), a, atol=1e-9)


def test_bad_input():
    with pytest.raises(ValueError, match="max_angle"):
        pose.pose_bounds(np.zeros(3), np.ones(3), max_angle=2.0)
