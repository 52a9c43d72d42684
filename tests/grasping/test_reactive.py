"""The reactive grasp controller's pieces (mpjax.grasping.reactive; Kroemer et al. 2010 §3)."""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np
import pytest

from mpjax.grasping import reactive as R
from mpjax.primitives import dmp
from tasks import dmp_presets

CFG = dmp_presets.GRASP.config(n_dims=3)
PARAMS = R.default_detractor_params(dtype=jnp.float32)


def _edge(point, direction, n=11, spacing=0.01):
    """Edgels (n, 3) along a line through ``point`` with unit ``direction``."""
    d = np.asarray(direction, np.float32) / np.linalg.norm(direction)
    t = (np.arange(n) - n // 2) * spacing
    v = np.asarray(point, np.float32)[None, :] + t[:, None] * d[None, :]
    return jnp.asarray(v), jnp.asarray(np.broadcast_to(d, v.shape).copy()), jnp.ones((n,), bool)


def test_task_frame_is_orthonormal_with_x_against_the_approach_and_y_towards_the_goal():
    s, g, a = jnp.array([0.3, -0.2, 0.4]), jnp.array([0.0, 0.05, 0.1]), jnp.array([0.2, 0.1, -1.0])
    r = R.task_frame(s, g, a)
    np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-6)
    assert float(jnp.linalg.det(r)) == pytest.approx(1.0, abs=1e-6)
    np.testing.assert_allclose(r[:, 0], -a / jnp.linalg.norm(a), atol=1e-6)
    xi = r.T @ (g - s)  # in the task frame: Y towards the goal, Z = 0
    assert float(xi[1]) > 0 and abs(float(xi[2])) < 1e-6
    degenerate = R.task_frame(s, s + 0.2 * a, a)  # the goal straight along the approach line
    np.testing.assert_allclose(degenerate.T @ degenerate, np.eye(3), atol=1e-6)
    np.testing.assert_allclose(degenerate[:, 0], -a / jnp.linalg.norm(a), atol=1e-6)


def test_robust_amplitude_interpolates_between_the_new_and_the_training_amplitude():
    g, y0, gt, y0t = jnp.array([0.3, -0.1]), jnp.array([0.1, 0.2]), jnp.array([0.5, 0.4]), jnp.array([0.0, 0.0])
    np.testing.assert_allclose(R.robust_amplitude(g, y0, gt, y0t, 1.0), jnp.abs(g - y0), atol=1e-7)
    np.testing.assert_allclose(R.robust_amplitude(g, y0, gt, y0t, 0.0), jnp.abs(gt - y0t), atol=1e-7)
    a = R.robust_amplitude(g, y0, gt, y0t, 0.25)
    np.testing.assert_allclose(a, jnp.abs(0.25 * (g - y0) + 0.75 * (gt - y0t)), atol=1e-7)
    assert np.all(np.asarray(a) >= 0)  # never reverses the approach
    with pytest.raises(ValueError, match="eta"):
        R.robust_amplitude(g, y0, gt, y0t, 1.5)


def test_strength_follows_its_profile_and_vanishes_with_the_phase():
    u = jnp.linspace(0.0, 1.0, 101)
    x = dmp.phase(CFG, 1.0, u)
    for profile, tol in ((R.REACH_PROFILE, 0.01), (R.FINGER_PROFILE, 0.06)):
        s = R.strength(CFG, R.fit_strength(CFG, profile), x)
        assert float(jnp.max(jnp.abs(s - profile(u)))) < tol
        assert float(jnp.min(s)) >= 0.0
        assert float(R.strength(CFG, R.fit_strength(CFG, profile), jnp.asarray(1e-6))) < 1e-3
    reach = R.strength(CFG, R.fit_strength(CFG, R.REACH_PROFILE), x)
    finger = R.strength(CFG, R.fit_strength(CFG, R.FINGER_PROFILE), x)
    early, late = u < 0.7, (u >= 0.7) & (u <= 0.9)
    assert float(jnp.mean(reach[early])) > 0.95 and float(jnp.mean(reach[late])) < 0.5  # reach: first 70 %
    assert float(jnp.mean(finger[late])) > 0.95 and float(jnp.mean(finger[u < 0.55])) < 0.01  # fingers: last 30 %


def test_detractors_push_away_from_an_edge_and_vanish_far_from_it():
    v, e, valid = _edge([0.0, 0.0, 0.0], [0.0, 0.0, 1.0])  # an edge along world z through the origin
    frame = R.task_frame(jnp.zeros(3), jnp.array([0.0, 0.3, 0.0]), jnp.array([0.0, 0.0, -1.0]))  # x_p = z
    near, far = jnp.array([0.01, 0.02, 0.0]), jnp.array([0.3, 0.3, 0.0])
    acc = R.reach_detractor(near, v, e, valid, PARAMS, frame)
    world = frame @ acc
    assert float(acc[0]) == 0.0  # the approach axis is kept
    assert float(jnp.dot(world, near)) > 0  # away from the edge line (radially, here ⟂ z)
    np.testing.assert_allclose(jnp.cross(world, near)[2], 0.0, atol=1e-6)
    assert float(jnp.linalg.norm(R.reach_detractor(far, v, e, valid, PARAMS, frame))) < 1e-12
    f = [float(R.finger_detractor(jnp.array([d, 0.0, 0.0]), v, e, valid, PARAMS)) for d in (0.0, 0.01, 0.08)]
    assert f[0] > f[1] > f[2] >= 0.0  # an opening push that falls off with the distance
    assert f[2] < 1e-2 * f[0]
    none = jnp.zeros_like(valid)
    assert float(R.finger_detractor(near, v, e, none, PARAMS)) == 0.0  # no valid edgel, no force
    assert float(jnp.linalg.norm(R.reach_detractor(near, v, e, none, PARAMS, frame))) == 0.0


def test_contact_line_is_the_papers_formula_and_the_preshape_puts_the_tip_on_it():
    finger = R.FingerGeometry(proximal=0.07, distal=0.056, bend=0.7, coupling=1 / 3, max_flex=2.4)
    config = R.PreshapeConfig()
    phi, b = 0.3, 0.06  # the line y = tan(φ) x + b in the finger frame, near the fingertip's path
    v, e, valid = _edge([0.0, b, 0.0], [math.cos(phi), math.sin(phi), 0.0], n=9, spacing=0.008)
    got_phi, p_y, n, c, _, coherence = R.contact_line(config, v, e, valid)
    assert float(coherence) > 0.99  # one straight edge
    assert float(got_phi) == pytest.approx(phi, abs=1e-5)
    w = np.exp(-np.sum((np.asarray(v) / np.asarray(config.sigma)) ** 2, axis=1))
    vv, slope = np.asarray(v), np.tan(np.arctan2(e[:, 1], e[:, 0])).mean()
    paper = np.sum(w * (vv[:, 1] - slope * vv[:, 0])) / w.sum()  # p̃_y of the paper
    assert float(p_y) == pytest.approx(paper, abs=1e-6) and float(p_y) == pytest.approx(b, abs=1e-6)
    flex, used = R.preshape_flex(config, finger, v, e, valid, jnp.asarray(0.5))
    assert bool(used) and 0.0 < float(flex) < finger.max_flex
    tip = finger.tip(flex)
    assert float(tip[1] - math.tan(phi) * tip[0]) == pytest.approx(b, abs=1e-5)  # on the line
    # the first crossing: no smaller flex reaches the line
    side = finger.tip(jnp.linspace(0.0, float(flex) - 1e-3, 50)) @ n - c
    assert bool(jnp.all(jnp.sign(side) == jnp.sign(side[0])))
    flex0, used0 = R.preshape_flex(config, finger, v, e, jnp.zeros_like(valid), jnp.asarray(0.5))
    assert not bool(used0) and float(flex0) == 0.5  # no edgel nearby: the demonstrated preshape
    far_v = v + jnp.array([[1.0, 1.0, 0.0]])
    assert not bool(R.preshape_flex(config, finger, far_v, e, valid, jnp.asarray(0.5))[1])


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda: R.StrengthProfile(hold_end=0.0), "hold_end"),
        (lambda: R.StrengthProfile(rise_start=0.8, hold_end=0.7), "rise_start"),
        (lambda: R.FingerGeometry(proximal=0.0), "proximal"),
        (lambda: R.PreshapeConfig(sigma=(0.04, 0.04)), "sigma"),
        (lambda: R.PreshapeConfig(grid=1), "grid"),
        (lambda: R.default_detractor_params(reach_length=-1.0), "reach_length"),
        (lambda: R.default_detractor_params(scene_finger_length=0.0), "scene_finger_length"),
        (lambda: R.PreshapeConfig(min_coherence=1.5), "min_coherence"),
        (lambda: R.fit_strength(CFG, R.REACH_PROFILE, n_points=1), "n_points"),
    ],
)
def test_bad_input_is_a_value_error_naming_it(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_robust_amplitude_keeps_the_approach_of_figs_6_and_7():
    from tasks import grasp_scene, grasp_task
    from tasks.experiments import grasp_clutter

    config = grasp_task.controller_config(grasp_scene.make_scene("box", seed=0, n_clutter=0))
    study = grasp_clutter.amplitude_study(config, grasp_task.demonstration(config))
    assert study["cases"] == 11
    assert study["robust_reversed"] == 0 and study["standard_reversed"] >= 4  # the goals behind the start
    assert study["robust_max_angle_deg"] < 5.0 and study["robust_max_end_error"] < 1e-3
    assert study["overshoot_ratio"] < 0.8
