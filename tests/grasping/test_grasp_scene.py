"""Grasp scenes (tasks/grasp_scene.py): every object with clutter loads in MuJoCo C and MJX,
MJX matches MuJoCo C over a scripted grasp in float64, the clutter is deterministic per seed
and 5–15 cm from the target, the ids point at the right things, bad input raises.

The float64 cross-check runs in a subprocess with JAX_ENABLE_X64=1 (``python -m
tests.grasping.test_grasp_scene`` prints its JSON), as tests/test_sim.py does: switching x64 on
and off inside one process makes jax reuse an MJX sub-computation lowered for the other
precision. The subprocess starts with the module (fixture ``crosscheck_process``) and
compiles one MJX program (a ``lax.scan`` of ``mjx.step``) while the other tests run. It uses
the clutter-free box scene: the clutter slots add capsule–cylinder pairs, whose MJX collider
(a signed-distance descent) about doubles the compile time; measured once, the cluttered box
scene matches MuJoCo C on this grasp equally well (2.3e-11: its clutter is never touched), and
the pairs that do not match to rounding are listed in the module docstring of
tasks/grasp_scene.py.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest
from scipy.spatial import cKDTree

from mpjax import sim
from tasks import grasp_scene as gs

ROOT = Path(__file__).resolve().parents[2]
ALLOWED_GEOMS = {
    int(mujoco.mjtGeom.mjGEOM_PLANE),
    int(mujoco.mjtGeom.mjGEOM_SPHERE),
    int(mujoco.mjtGeom.mjGEOM_CAPSULE),
    int(mujoco.mjtGeom.mjGEOM_BOX),
    int(mujoco.mjtGeom.mjGEOM_CYLINDER),
}
SPEC_MASS = {"box": 0.25, "can": 0.15, "paddle": 0.09}
CROSSCHECK_STEPS = 200  # 0.4 s at 2 ms: descend, close (fingertips touch at step ≈ 80), lift


def scripted_grasp(scene: gs.GraspScene, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """``(ctrl (steps, nu), qpos0 (nq,))`` of a top grasp of the box across its 7 cm side: the
    hand (yaw π/2, fingers open at flex 0.7) descends from z = 0.18 to 0.15 in 0.06 s, the
    fingers close towards flex 1.6 from 0.04 s to 0.2 s, the hand lifts to z = 0.19 from 0.25 s
    to 0.4 s."""
    ids, t = scene.ids, np.arange(steps) * scene.mj_model.opt.timestep
    ctrl = np.tile(scene.home_ctrl, (steps, 1))
    ctrl[:, ids.hand_actuators[2]] = np.interp(t, [0.0, 0.06, 0.25, 0.4], [0.18, 0.15, 0.15, 0.19])
    ctrl[:, ids.hand_actuators[3]] = math.pi / 2
    ctrl[:, list(ids.flex_actuators)] = np.interp(t, [0.0, 0.04, 0.2], [0.7, 0.7, 1.6])[:, None]
    qpos = scene.mj_model.qpos0.copy()
    qpos[ids.hand_qpos[2]], qpos[ids.hand_qpos[3]] = 0.18, math.pi / 2
    qpos[list(ids.flex_qpos)] = 0.7
    qpos[list(ids.distal_qpos)] = 0.7 * gs.DIST_RATIO
    return ctrl, qpos


def crosscheck(steps: int = CROSSCHECK_STEPS) -> dict[str, float]:
    """MJX (float64) vs MuJoCo C on :func:`scripted_grasp` of the clutter-free box scene: the
    maximum |Δqpos| over all steps, and what MuJoCo C's grasp did (fingertip–object contacts at
    the end, the box's rise)."""
    import jax
    import jax.numpy as jnp

    if not jax.config.jax_enable_x64:
        raise RuntimeError("run with JAX_ENABLE_X64=1")
    scene = gs.make_scene("box", n_clutter=0)
    m, ids = scene.mj_model, scene.ids
    ctrl, qpos0 = scripted_grasp(scene, steps)

    d = mujoco.MjData(m)
    d.qpos[:] = qpos0
    c_qpos = np.empty((steps, m.nq))
    for k in range(steps):
        d.ctrl[:] = ctrl[k]
        mujoco.mj_step(m, d)
        c_qpos[k] = d.qpos
    tips, obj = set(ids.fingertip_geoms), set(ids.object_geoms)
    touching = {
        c.geom1 if c.geom1 in tips else c.geom2
        for c in d.contact[: d.ncon]
        if {c.geom1, c.geom2} & tips and {c.geom1, c.geom2} & obj
    }

    model = sim.put_model(m)

    def body(data, u):
        data = sim.step(model, data.replace(ctrl=u))
        return data, data.qpos

    data0 = sim.make_data(model).replace(qpos=jnp.asarray(qpos0))
    mjx_qpos = np.asarray(jax.jit(lambda d0, us: jax.lax.scan(body, d0, us)[1])(data0, jnp.asarray(ctrl)))
    z = ids.object_qpos + 2
    return {
        "max_qpos_error": float(np.abs(mjx_qpos - c_qpos).max()),
        "fingertips_on_object": len(touching),
        "object_rise": float(c_qpos[-1, z] - qpos0[z]),
        "dtype": str(mjx_qpos.dtype),
    }


@pytest.fixture(scope="module", autouse=True)
def crosscheck_process(request):
    """The float64 cross-check's subprocess (``python -m tests.grasping.test_grasp_scene``),
    started before this module's first test when the cross-check is selected, so that its MJX
    compilation overlaps the other tests; None otherwise."""
    if not any(item.name.startswith("test_mjx_matches_mujoco_c") for item in request.session.items):
        yield None
        return
    path = os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH", "")) if p)
    env = {**os.environ, "JAX_ENABLE_X64": "1", "JAX_PLATFORMS": "cpu", "PYTHONPATH": path}
    cmd = [sys.executable, "-m", "tests.grasping.test_grasp_scene"]
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    yield proc
    if proc.poll() is None:  # the test did not collect it (it failed early)
        proc.kill()
        proc.communicate()


# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", gs.OBJECTS)
def test_scene_with_clutter_loads_in_mujoco_c_and_mjx(name):
    scene = gs.make_scene(name, seed=3)
    m, ids = scene.mj_model, scene.ids
    assert set(np.asarray(m.geom_type).tolist()) <= ALLOWED_GEOMS
    assert not np.asarray(m.geom_contype).any() and not np.asarray(m.geom_conaffinity).any()  # only the pairs collide
    assert m.opt.timestep == pytest.approx(0.002)
    assert 3 <= sum(ids.clutter_active) <= 6 and len(scene.clutter) == sum(ids.clutter_active)
    assert float(m.body_subtreemass[ids.object_body]) == pytest.approx(SPEC_MASS[name])
    friction = np.asarray(m.pair_friction)
    assert ((friction[:, 0] >= 0.8) & (friction[:, 0] <= 1.0)).all() and np.allclose(friction[:, 2], 0.01)
    pairs = {
        frozenset((int(a), int(b))): int(c) for a, b, c in zip(m.pair_geom1, m.pair_geom2, m.pair_dim, strict=True)
    }
    palm_box, hand = ids.palm_geoms[0], ids.palm_geoms[1:] + ids.finger_geoms
    assert {g for p in pairs if palm_box in p for g in p - {palm_box}} == {
        ids.table_geom
    }  # the box meets the table only
    assert all(pairs[frozenset((h, g))] == 4 for h in hand for g in ids.object_geoms)  # every one, with torsion
    assert all(pairs[frozenset((h, c))] == 3 for h in hand for c in ids.clutter_geoms)

    # MuJoCo C: 0.2 s holding the home pose; the object rests, nothing touches the hand
    d = mujoco.MjData(m)
    d.ctrl[:] = scene.home_ctrl
    obj = slice(ids.object_qpos, ids.object_qpos + 3)
    start = d.qpos[obj].copy()
    for _ in range(100):
        mujoco.mj_step(m, d)
    assert np.isfinite(d.qpos).all()
    np.testing.assert_allclose(d.qpos[list(ids.hand_qpos)], scene.home_ctrl[list(ids.hand_actuators)], atol=1e-6)
    assert np.abs(d.qpos[obj] - start).max() < 1e-3
    hand = set(ids.hand_geoms)
    assert not any({c.geom1, c.geom2} & hand for c in d.contact[: d.ncon])

    # MJX accepts it (put_model raises for a geom pair it cannot collide) and sizes its contacts
    model = sim.put_model(m)
    data = sim.make_data(model)
    assert model.npair == m.npair and data.qpos.shape == (m.nq,)


def test_ids_name_the_parts():
    scene = gs.make_scene("paddle", seed=0)
    m, ids = scene.mj_model, scene.ids

    def names(kind, idx):
        return [mujoco.mj_id2name(m, kind, int(i)) for i in idx]

    joint_of_qpos = {int(m.jnt_qposadr[j]): j for j in range(m.njnt)}
    assert names(mujoco.mjtObj.mjOBJ_JOINT, [joint_of_qpos[a] for a in ids.hand_qpos]) == list(gs.BASE_JOINTS)
    assert [int(m.jnt_type[joint_of_qpos[a]]) for a in ids.hand_qpos] == [2, 2, 2, 3, 3, 3]  # slide ×3, hinge ×3
    assert names(mujoco.mjtObj.mjOBJ_JOINT, [joint_of_qpos[a] for a in ids.flex_qpos]) == [
        "f1_flex",
        "f2_flex",
        "f3_flex",
    ]
    assert names(mujoco.mjtObj.mjOBJ_JOINT, [joint_of_qpos[a] for a in ids.spread_qpos]) == ["f1_spread", "f2_spread"]
    assert names(mujoco.mjtObj.mjOBJ_GEOM, ids.fingertip_geoms) == ["f1_dist", "f2_dist", "f3_dist"]
    assert names(mujoco.mjtObj.mjOBJ_GEOM, ids.object_geoms) == ["object_blade", "object_handle"]
    assert names(mujoco.mjtObj.mjOBJ_GEOM, [ids.table_geom, *ids.riser_geoms]) == ["table", "riser0", "riser1"]
    assert int(m.jnt_type[joint_of_qpos[ids.object_qpos]]) == int(mujoco.mjtJoint.mjJNT_FREE)
    for act, qadr in zip(ids.hand_actuators + ids.flex_actuators, ids.hand_qpos + ids.flex_qpos, strict=True):
        assert int(m.jnt_qposadr[m.actuator_trnid[act, 0]]) == qadr
    assert int(m.jnt_qposadr[m.actuator_trnid[ids.spread_actuator, 0]]) == ids.spread_qpos[0]
    assert gs.make_scene("box", n_clutter=0).ids.riser_geoms == ()

    # the hand: fingers 1 and 2 opposite finger 3 at spread 0, facing each other at spread π/2;
    # the distal joint follows the proximal at 1/3; the fingertips meet near flex 1.4
    d = mujoco.MjData(m)
    for spread, flex in ((0.0, 1.0), (math.pi / 2, 1.0), (0.0, 1.4)):
        d.qpos[list(ids.flex_qpos)], d.qpos[list(ids.distal_qpos)], d.qpos[list(ids.spread_qpos)] = (
            flex,
            flex / 3,
            spread,
        )
        mujoco.mj_forward(m, d)
        tips = d.site_xpos[list(ids.tip_sites)] - d.site_xpos[ids.palm_site]
        assert (tips[:, 2] < -0.1).all()  # below the palm, along the approach direction −z_h
        if spread == 0.0 and flex == 1.0:
            assert tips[0, 0] < -0.04 and tips[1, 0] < -0.04 and tips[2, 0] > 0.04 and tips[0, 1] > 0 > tips[1, 1]
        elif spread > 0:
            assert tips[0, 1] > 0.04 and tips[1, 1] < -0.04 and abs(tips[0, 0] - tips[1, 0]) < 1e-9
        else:
            assert np.abs(tips[:, 0]).max() < 0.01
    d = mujoco.MjData(m)
    d.ctrl[:] = scene.home_ctrl
    d.ctrl[list(ids.flex_actuators)] = 1.2
    for _ in range(250):
        mujoco.mj_step(m, d)
    np.testing.assert_allclose(d.qpos[list(ids.distal_qpos)], d.qpos[list(ids.flex_qpos)] / 3, atol=2e-3)
    np.testing.assert_allclose(d.qpos[list(ids.spread_qpos)], 0.0, atol=1e-6)


def _footprint_points(m, geom: int, step: float = 0.002) -> np.ndarray:
    """Points (N, 2) whose set contains the boundary of the geom's horizontal footprint (and
    lies inside it): read from the compiled model, independently of the generator."""
    pos, mat, size = np.asarray(m.geom_pos[geom]), np.asarray(m.geom_quat[geom]), np.asarray(m.geom_size[geom])
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, mat)
    rot = rot.reshape(3, 3)
    body = int(m.geom_bodyid[geom])
    if body:  # object geoms: body frame at the object's nominal pose (qpos0)
        d = mujoco.MjData(m)
        mujoco.mj_forward(m, d)
        pos, rot = d.geom_xpos[geom], d.geom_xmat[geom].reshape(3, 3)
    kind = int(m.geom_type[geom])
    phi = np.linspace(0, 2 * np.pi, 180, endpoint=False)
    circle = np.stack([np.cos(phi), np.sin(phi)], -1)
    if kind == mujoco.mjtGeom.mjGEOM_BOX:
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * size
        xy = (corners @ rot.T + pos)[:, :2]
        edges = [(xy[i], xy[j]) for i in range(8) for j in range(i) if bin(i ^ j).count("1") == 1]  # the 12 edges
        return np.concatenate([a + np.linspace(0, 1, 100)[:, None] * (b - a) for a, b in edges])
    if kind == mujoco.mjtGeom.mjGEOM_CYLINDER:  # upright in these scenes
        return pos[:2] + size[0] * circle
    # capsule: the union of discs along its axis' projection
    a, b = pos + rot[:, 2] * size[1], pos - rot[:, 2] * size[1]
    n = max(2, int(np.linalg.norm((b - a)[:2]) / step))
    centres = a[:2] + np.linspace(0, 1, n)[:, None] * (b - a)[:2]
    return (centres[:, None, :] + size[0] * circle[None]).reshape(-1, 2)


def _min_distance(p: np.ndarray, q: np.ndarray) -> float:
    return float(cKDTree(q).query(p)[0].min())


@pytest.mark.parametrize("name", gs.OBJECTS)
def test_clutter_is_deterministic_per_seed_and_5_to_15_cm_from_the_target(name):
    first = gs.make_scene(name, seed=11)
    assert gs.make_scene(name, seed=11).xml == first.xml
    other = gs.make_scene(name, seed=12)
    assert other.xml != first.xml
    # every cluttered scene of one object has the same structure, so their mjx.Models stack
    for field in ("geom_type", "pair_geom1", "pair_geom2", "body_parentid"):
        np.testing.assert_array_equal(getattr(other.mj_model, field), getattr(first.mj_model, field))
    for scene in (first, other, gs.make_scene(name, seed=13, n_clutter=6)):
        m, ids = scene.mj_model, scene.ids
        obj = np.concatenate([_footprint_points(m, g) for g in ids.object_geoms])
        placed = [g for g, on in zip(ids.clutter_geoms, ids.clutter_active, strict=True) if on]
        assert 3 <= len(placed) <= 6
        outlines = [_footprint_points(m, g) for g in placed]
        for g, outline, item in zip(placed, outlines, scene.clutter, strict=True):
            gap = _min_distance(outline, obj)
            assert 0.05 - 2e-3 <= gap <= 0.15 + 2e-3, (scene.seed, item)
            assert gap == pytest.approx(item.gap, abs=2e-3)
            np.testing.assert_allclose(m.geom_pos[g], item.pos, atol=1e-9)
            assert m.geom_pos[g][2] == pytest.approx(
                m.geom_size[g][-1 if item.kind == "box" else 1]
            )  # stands on the table
        for i in range(len(outlines)):
            for j in range(i):
                assert _min_distance(outlines[i], outlines[j]) > 0.0
        for g, on in zip(ids.clutter_geoms, ids.clutter_active, strict=True):
            assert on or m.geom_pos[g][2] < -5  # parked under the table
    counts = {len(gs.scene_xml(name, seed=s)[1]) for s in range(12)}
    assert counts <= {3, 4, 5, 6} and len(counts) > 1


def test_bad_input_raises_value_error():
    with pytest.raises(ValueError, match=r"object='mug'.*'box', 'can', 'paddle'"):
        gs.make_scene("mug")
    for bad in (1, 2, 7, -1, 2.5, True, "4"):
        with pytest.raises(
            ValueError, match=rf"n_clutter={bad!r}: allowed are an integer 3\.\.6, 0 \(no clutter\) or None"
        ):
            gs.scene_xml("box", n_clutter=bad)
    for bad in (-1, 1.5, "0", None):
        with pytest.raises(ValueError, match=rf"seed={bad!r} must be a non-negative integer"):
            gs.make_scene("can", seed=bad)
    with pytest.raises(ValueError, match="object=3"):
        gs.object_footprint_distance(3, np.zeros((1, 2)))


@pytest.mark.slow  # one MJX compilation in float64 (most of this file's time), in a subprocess started early
def test_mjx_matches_mujoco_c_on_a_scripted_grasp_in_float64(crosscheck_process):
    """200 steps (0.4 s) of a top grasp of the box that closes three fingertips on it and lifts
    it: MJX's qpos equals MuJoCo C's to rounding (measured: max |Δqpos| 2.3e-11, in the box's
    tilt while it rests on its 4 table contacts; the hand's coordinates agree to 3e-13). The
    pairs in contact (capsule–box, plane–box) have the same closed-form collider in both
    engines, and the Euler integrator avoids the one known difference of the integrators
    (MJX's implicitfast keeps the velocity terms of force-clamped actuators)."""
    out, err = crosscheck_process.communicate(timeout=600)
    assert crosscheck_process.returncode == 0, out[-2000:] + err[-4000:]
    result = json.loads(out.strip().splitlines()[-1])
    assert result["dtype"] == "float64", result
    assert result["fingertips_on_object"] == 3 and result["object_rise"] > 0.02, result  # the grasp did grasp
    assert result["max_qpos_error"] < 1e-8, result


if __name__ == "__main__":
    print(json.dumps(crosscheck()))
