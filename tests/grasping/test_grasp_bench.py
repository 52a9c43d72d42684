"""The ``grasp`` benchmark's peer (tasks/grasp_mujoco.py): the NumPy port of the reactive grasp
controller's ``act`` against the JAX one, and one attempt of it on MuJoCo C.

No MJX program is compiled: the JAX side is ``jit(vmap(policy.init))`` and ``jit(vmap(policy.act))``
on synthetic observations (points placed among the scene's edgels, so the detractor fields are
not zero), with attempts put in every stage; the end-to-end attempt runs the NumPy controller on
``mujoco.rollout``.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from mpjax.grasping import controller as C
from mpjax.grasping import edges
from tasks import grasp_mujoco as G
from tasks import grasp_scene, grasp_task

STEPS = 8


@pytest.fixture(scope="module")
def port():
    scene = grasp_scene.make_scene("box", seed=0)
    config = grasp_task.controller_config(scene)
    params = grasp_task.default_params(config)
    policy = C.ReactiveGrasp(config)
    p0, r0 = grasp_task.designed_grasp("box", 0)
    p1, r1 = grasp_task.designed_grasp("box", 1)
    # attempts: reach (reactive), close, reach (counterfactual), reach ending in 2 steps, lift,
    # lift ending in 4 steps
    pos = np.stack([p0, p1, p0, p1 + np.array([0.02, 0.0, 0.0]), p0, p1])
    rot = np.stack([r0, r1, r0, r1, r0, r1])
    flags = np.array([1.0, 1.0, 0.0, 1.0, 1.0, 1.0])
    batch = grasp_task.attempts(edges.scene_model(scene), pos, rot, flags)
    b = pos.shape[0]
    qpos0 = np.asarray(scene.mj_model.qpos0)
    a = scene.ids.object_qpos
    obs0 = np.zeros((b, C.OBS_SIZE), np.float32)
    obs0[:, 0:3] = grasp_scene.HAND_START
    obs0[:, 6:9] = grasp_task.START_FLEX
    obs0[:, 12:19] = qpos0[a : a + 7]
    obs0[:, 19:28] = np.tile(grasp_scene.HAND_START, 3) + np.array(
        [-0.15, 0.03, -0.05, -0.15, -0.03, -0.05, 0.15, 0, -0.05]
    )
    keys = jax.random.split(jax.random.PRNGKey(0), b)
    init = jax.jit(jax.vmap(policy.init, in_axes=(0, (None, 0), 0)))
    st = init(keys, (params, batch), jnp.asarray(obs0))
    cfg = config
    stage = jnp.asarray([C.REACH, C.CLOSE, C.REACH, C.REACH, C.LIFT, C.LIFT], jnp.int32)
    t = st.motion.t.at[3].set(cfg.tau + cfg.settle - 1.6 * cfg.dt).at[0].set(0.6).at[2].set(0.6)
    st = dataclasses.replace(
        st,
        stage=stage,
        stage_time=st.stage_time.at[1].set(0.4).at[4].set(0.3).at[5].set(cfg.lift_time + cfg.hold_time - 3.6 * cfg.dt),
        motion=dataclasses.replace(st.motion, t=t),
        flex_cmd=st.flex_cmd.at[1].set(jnp.asarray([0.9, 0.7, 1.1])),
    )
    return {"scene": scene, "config": config, "params": params, "policy": policy, "batch": batch, "state": st}


def _observations(port, st_np: G.NumpyState, rng: np.random.Generator) -> np.ndarray:
    """Synthetic observations: the palm near a scene edgel, the fingertips near object edgels (so the
    reach and both finger fields act), random flexes, velocities, object pose and contact flags."""
    b = st_np.size
    obs = np.zeros((b, C.OBS_SIZE))
    pick_scene = [rng.choice(np.flatnonzero(st_np.valid[i] & ~st_np.object[i])) for i in range(b)]
    pick_obj = [rng.choice(np.flatnonzero(st_np.object[i]), 3) for i in range(b)]
    v = np.moveaxis(st_np.positions, 0, 2)  # (B, E', 3)
    palm = v[np.arange(b), pick_scene] + rng.normal(0, 0.02, (b, 3))
    tips = np.stack([v[i, pick_obj[i]] for i in range(b)]) + rng.normal(0, 0.01, (b, 3, 3))
    obs[:, 0:3] = palm
    obs[:, 3:6] = rng.normal(0, 0.2, (b, 3))
    obs[:, 6:9] = rng.uniform(0.0, 1.5, (b, 3))
    obs[:, 9:12] = rng.normal(0, 0.5, (b, 3))
    qpos0 = np.asarray(port["scene"].mj_model.qpos0)
    a = port["scene"].ids.object_qpos
    obs[:, 12:19] = qpos0[a : a + 7]
    obs[:, 14] += rng.uniform(0.0, 0.1, b)  # the object's height
    obs[:, 19:28] = tips.reshape(b, 9)
    obs[:, 28:34] = rng.integers(0, 2, (b, 6))
    return obs


def test_numpy_act_matches_jax_act_in_every_stage(port):
    policy, params, batch = port["policy"], port["params"], port["batch"]
    st_j = port["state"]
    numpy_policy = G.NumpyGrasp(port["config"], params)
    st_n = numpy_policy.state(st_j, batch.reactive)
    act = jax.jit(jax.vmap(policy.act, in_axes=((None, 0), 0, 0, None, None)))
    rng = np.random.default_rng(0)
    stages = set()
    for n in range(STEPS):
        obs = _observations(port, st_n, rng)
        if n == 0:  # the fields are not zero where they are tested, and off for the counterfactual
            rows = np.flatnonzero(st_n.stage == C.REACH)
            c = numpy_policy.coupling(st_n, obs, rows)
            assert np.abs(c[rows != 2]).max() > 0.05
            assert np.all(c[rows == 2] == 0.0)
        stages |= set(st_n.stage.tolist())
        u_j, st_j, _ = act((params, batch), st_j, jnp.asarray(obs, jnp.float32), jnp.int32(n), jax.random.PRNGKey(0))
        u_n, st_n = numpy_policy.act(st_n, obs)
        np.testing.assert_allclose(u_n, np.asarray(u_j), atol=1e-4, err_msg=f"step {n}")
        np.testing.assert_array_equal(st_n.stage, np.asarray(st_j.stage))
        np.testing.assert_array_equal(st_n.stalled, np.asarray(st_j.stalled))
        np.testing.assert_array_equal(st_n.clutter_steps, np.asarray(st_j.clutter_steps))
    stages |= set(st_n.stage.tolist())
    assert stages == {C.REACH, C.CLOSE, C.LIFT, C.DONE}  # every branch ran; attempts 3 and 5 moved on
    out_j = C.outcome(port["config"], st_j)
    out_n = numpy_policy.outcome(st_n)
    for name in ("rise", "finger_motion"):
        np.testing.assert_allclose(out_n[name], np.asarray(getattr(out_j, name)), atol=1e-5)
    for name in ("fingers_on_object", "clutter_contact", "object_contact", "support_contact", "finished"):
        np.testing.assert_array_equal(out_n[name], np.asarray(getattr(out_j, name)))


def test_port_helpers_match_the_jax_ones():
    from mpjax.grasping.pose import _exp_so3, _log_so3

    rng = np.random.default_rng(1)
    w = np.concatenate([rng.normal(0, 1.0, (6, 3)), [[0.0, 0.0, 1e-6], [0.0, np.pi - 1e-4, 0.0]]])
    r = G.exp_so3(w)
    np.testing.assert_allclose(r, np.stack([np.asarray(_exp_so3(jnp.asarray(v, jnp.float32))) for v in w]), atol=1e-5)
    np.testing.assert_allclose(
        G.log_so3(r), np.stack([np.asarray(_log_so3(jnp.asarray(m, jnp.float32))) for m in r]), atol=2e-3
    )
    np.testing.assert_allclose(G.exp_so3(G.log_so3(r)), r, atol=1e-12)


def test_bad_input_is_refused(port):
    numpy_policy = G.NumpyGrasp(port["config"], port["params"])
    st_n = numpy_policy.state(port["state"], port["batch"].reactive)
    with pytest.raises(ValueError, match="obs has shape"):
        numpy_policy.act(st_n, np.zeros((2, C.OBS_SIZE)))
    with pytest.raises(ValueError, match="batched state"):
        numpy_policy.state(jax.tree.map(lambda x: x[0], port["state"]), 1.0)
    with pytest.raises(ValueError, match="ControllerConfig"):
        G.NumpyGrasp("box", port["params"])


def test_designed_box_grasp_lifts_the_box_on_mujoco_c():
    scene = grasp_scene.make_scene("box", seed=0, n_clutter=0)
    config = grasp_task.controller_config(scene)
    # no noise, as the MJX controller test: the grasp must not depend on a lucky draw
    params, task = grasp_task.noise_free(grasp_task.default_params(config), grasp_task.make_task(scene, config))
    peer = G.MujocoPeer(scene, config, params, nthread=2, task=task)
    p, r = grasp_task.designed_grasp("box", 0)
    batch = grasp_task.attempts(edges.scene_model(scene), p[None], r[None])
    out = peer.run(jax.random.split(jax.random.PRNGKey(3), 1), batch)
    peer.close()
    assert bool(out["finished"][0]) and bool(out["success"][0]) and bool(out["finite"][0])
    assert out["reward"][0] > 0.5 and out["rise"][0] > 0.05 and out["fingers_on_object"][0] >= 2
    assert not out["object_contact"][0]  # the fingers did not touch the box before closing
    # the sensors' observation is the task's: at the end (the box held) flags from the contact
    # arrays with GraspTask's geom sets, tips from site_xpos
    m, d = peer.model, mujoco.MjData(peer.model)
    mujoco.mj_setState(m, d, peer.last_state[0], mujoco.mjtState.mjSTATE_FULLPHYSICS)
    mujoco.mj_forward(m, d)
    ids = scene.ids
    g1, g2 = d.contact.geom1[: d.ncon], d.contact.geom2[: d.ncon]

    def touch(a, b):
        a, b = set(a), set(b)
        return any((x in a and y in b) or (y in a and x in b) for x, y in zip(g1, g2, strict=True))

    fingers = [ids.finger_geoms[2 * k : 2 * k + 2] for k in range(3)]
    expected = [
        touch(ids.hand_geoms, ids.clutter_geoms),
        *(touch(f, ids.object_geoms) for f in fingers),
        touch(ids.palm_geoms, ids.object_geoms),
        touch(ids.hand_geoms, (ids.table_geom, *ids.riser_geoms)),
    ]
    state = np.empty((1, peer.nstate))
    mujoco.mj_getState(m, d, state[0], mujoco.mjtState.mjSTATE_FULLPHYSICS)
    obs = peer.observe(state, d.sensordata[None])
    np.testing.assert_array_equal(obs[0, 28:34] > 0.5, expected)
    assert sum(expected[1:4]) >= 2
    np.testing.assert_allclose(obs[0, 19:28], d.site_xpos[list(ids.tip_sites)].reshape(9), atol=1e-12)
