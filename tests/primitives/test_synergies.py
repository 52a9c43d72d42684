"""Kinematic synergies (mpjax.primitives.synergies) on the HOAP-2 stand-in (tasks.hoap2).

One compiled build serves the table tests: both synergies of double support with 8 entries per
direction (Δs = 0.125; the thesis' 40 only make the run longer, not the program), from the
nominal posture, and the same program again for single support (the support is traced).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from mpjax import sim
from mpjax.primitives import synergies as ks
from tasks import hoap2
from tasks import hoap2_task as ht

pytestmark = pytest.mark.xdist_group("hoap2")

ENTRIES = 8  # Δs = 0.125; tests/test_hoap2.py builds the same table (one program for both)


@pytest.fixture(scope="module")
def robot():
    mj_model = hoap2.load()
    model = sim.put_model(mj_model)
    config = hoap2.synergy_config(mj_model, entries=ENTRIES)
    q = jnp.asarray(hoap2.nominal_posture(), jnp.float32)
    build = ht.BUILD  # the module's jitted build: tests/test_hoap2.py reuses its program
    before = build._cache_size()
    double = build(model, config, hoap2.synergy_support(config, "double"), q)
    single = build(model, config, hoap2.synergy_support(config, "left"), q)
    outputs = jax.jit(ks.table_outputs, static_argnums=1)
    return {
        "mj": mj_model,
        "model": model,
        "config": config,
        "q": q,
        "double": double,
        "single": single,
        "out": outputs(model, config.robot, double),
        "out_single": outputs(model, config.robot, single),
        "programs": build._cache_size() - before,
    }


def test_jax_kinematics_equal_mujoco_on_random_postures(robot):
    mj, config = robot["mj"], robot["config"]
    lay = hoap2.layout(mj)
    frames = jax.jit(lambda q: ks.frames(robot["model"], config.robot, q))
    body_frames = jax.jit(lambda q: ks.body_frames(robot["model"], config.robot, q))
    data = mujoco.MjData(mj)
    rng = np.random.default_rng(0)
    for _ in range(3):
        q = rng.uniform(-0.6, 0.6, len(hoap2.JOINTS))
        data.qpos[:] = 0
        data.qpos[lay.root_qpos + 3] = 1.0
        data.qpos[list(lay.qpos)] = q
        mujoco.mj_kinematics(mj, data)
        mujoco.mj_comPos(mj, data)
        pos, rot = body_frames(jnp.asarray(q, jnp.float32))
        bodies = list(config.robot.bodies)
        np.testing.assert_allclose(np.asarray(pos), data.xpos[bodies], atol=2e-6)
        np.testing.assert_allclose(np.asarray(rot), data.xmat[bodies].reshape(-1, 3, 3), atol=2e-6)
        f = frames(jnp.asarray(q, jnp.float32))
        r_l, p_l = data.site_xmat[lay.left_sole].reshape(3, 3), data.site_xpos[lay.left_sole]
        com = data.subtree_com[lay.torso]  # the torso's subtree is the whole robot
        np.testing.assert_allclose(np.asarray(f["com"]), r_l.T @ (com - p_l), atol=2e-6)
        np.testing.assert_allclose(
            np.asarray(f["right_pos"]), r_l.T @ (data.site_xpos[lay.right_sole] - p_l), atol=2e-6
        )


def test_table_entries_meet_their_pcom_targets_upright_with_the_right_foot_restored(robot):
    s = ks.grid(ENTRIES)
    k = np.asarray(hoap2.SP_HALF)
    pc = np.asarray(robot["out"]["pcom"])
    for a in (0, 1):
        # entry j ≠ 0 is at k·s along its axis and at the SP centre along the other
        moved = s != 0
        np.testing.assert_allclose(pc[a, moved, a], k[a] * s[moved], atol=1e-3)
        np.testing.assert_allclose(pc[a, moved, 1 - a], 0.0, atol=1e-3)
    assert float(np.max(robot["out"]["torso"])) < np.radians(0.5)
    assert float(np.max(robot["out"]["foot_pos"])) < 1e-3
    assert float(np.max(robot["out"]["foot_rot"])) < np.radians(0.5)
    assert float(np.max(np.asarray(robot["double"].residual))) < 1e-5
    # single support: only the left leg moves, the left sole is the SP (half extents 4.75, 3.25 cm)
    pcs = np.asarray(robot["out_single"]["pcom"])
    np.testing.assert_allclose(pcs[0, -1, 0], hoap2.FOOT_LENGTH / 2, atol=1e-3)
    np.testing.assert_allclose(pcs[1, 0, 1], -hoap2.FOOT_WIDTH / 2, atol=1e-3)
    right = list(hoap2.joint_index(hoap2.RIGHT_LEG))
    assert float(np.abs(np.asarray(robot["single"].table)[:, :, right]).max()) == 0.0
    assert robot["programs"] <= 1, "double and single support share one compiled build"


def test_the_interpolated_synergy_is_zero_at_0_continuous_and_hits_its_entries(robot):
    syn = robot["double"]
    for a in (0, 1):
        np.testing.assert_array_equal(np.asarray(ks.offset(syn, a, 0.0)), 0.0)
        dense = np.linspace(-1, 1, 801)
        values = np.asarray(jax.vmap(lambda s, a=a: ks.offset(syn, a, s))(jnp.asarray(dense, jnp.float32)))
        # continuous: neighbouring samples differ by at most the steepest table slope × the spacing
        slope = np.abs(np.diff(np.asarray(syn.table[a]), axis=0)).max() * ENTRIES
        assert np.abs(np.diff(values, axis=0)).max() <= slope * (dense[1] - dense[0]) * 1.001
        for j, s in enumerate(ks.grid(ENTRIES)):
            np.testing.assert_allclose(np.asarray(ks.offset(syn, a, float(s))), np.asarray(syn.table[a, j]), atol=1e-6)
    both = ks.posture(syn, 0.5, -0.25)
    np.testing.assert_allclose(
        np.asarray(both), np.asarray(syn.q_init + ks.offset(syn, 0, 0.5) + ks.offset(syn, 1, -0.25)), atol=1e-7
    )


def test_bad_input_raises(robot):
    syn = robot["double"]
    with pytest.raises(ValueError, match=r"outside the synergy's range \[-1, 1\]"):
        ks.offset(syn, 0, 1.2)
    with pytest.raises(ValueError, match="outside"):
        ks.posture(syn, 0.0, float("nan"))
    np.testing.assert_array_equal(np.asarray(ks.offset(syn, 0, 1.2, clip=True)), np.asarray(syn.table[0, -1]))
    with pytest.raises(ValueError, match="axis=2"):
        ks.offset(syn, 2, 0.0)
    with pytest.raises(ValueError, match=r"joint names \['lleg_joint_9'\] are unknown"):
        hoap2.joint_index(["lleg_joint_9"])
    with pytest.raises(ValueError, match="joint='nope' is not in the model"):
        ks.robot_index(robot["mj"], ("nope",), "torso", "torso", "lsole", "rsole")
    with pytest.raises(ValueError, match="kind='both'"):
        hoap2.synergy_support(robot["config"], "both")
    with pytest.raises(ValueError, match="entries=0"):
        hoap2.synergy_config(robot["mj"], entries=0)
    with pytest.raises(ValueError, match="factor=-1"):
        hoap2.scale_fields(robot["mj"], -1)
