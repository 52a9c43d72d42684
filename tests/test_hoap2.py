"""The HOAP-2 stand-in (tasks.hoap2), its balance task on both engines (tasks.hoap2_task) and the
synergy balance controller (mpjax.primitives.synergy_control).

One MJX program serves the engine tests: two 0.4 s episodes (calm; a 40 N push at the torso that
topples the robot), run twice with different disturbances; MuJoCo C runs the same episodes.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from mpjax import rollout, sim
from mpjax.primitives import synergies as ks
from mpjax.primitives import synergy_control as sc
from tasks import hoap2
from tasks import hoap2_task as ht

pytestmark = pytest.mark.xdist_group("hoap2")

T = 50  # control steps: 0.4 s


@pytest.fixture(scope="module")
def setup():
    mj_model = hoap2.load()
    model = sim.put_model(mj_model)
    config = hoap2.synergy_config(mj_model, entries=8)  # as tests/primitives/test_synergies.py
    q = jnp.asarray(hoap2.nominal_posture(), jnp.float32)
    # a table from the nominal posture: the controller tests need a synergy, not the thesis' (the
    # program is tests/primitives/test_synergies.py's: same config, same jitted function)
    syn = ht.BUILD(model, config, hoap2.synergy_support(config), q)
    return {"mj": mj_model, "model": model, "config": config, "syn": syn, "q": np.asarray(q)}


def _episodes(setup, push: float):
    b = 2
    wind = np.zeros((b, T, 3))
    wind[1, 5:, 0] = push  # episode 1: pushed forwards from 40 ms on
    params = ht.batch_params(
        b,
        setup["syn"],
        gains=(20.0, 0.0),
        reference=np.zeros((T, 2)),
        program=np.broadcast_to(setup["q"], (T, 25)),
        mask=np.r_[0, np.ones(12), np.zeros(12)],
        s0=np.zeros(2),
        enabled=1.0,
        half_extent=hoap2.SP_HALF,
    )
    args = (
        np.broadcast_to(setup["q"], (b, 25)),
        np.broadcast_to(setup["syn"].origin, (b, 3)),
        np.zeros((b, T, 2)),
        wind,
    )
    return params, args


@pytest.fixture(scope="module")
def engines(setup):
    params, args = _episodes(setup, 40.0)
    mjx = ht.run_episodes("mjx", setup["mj"], sc.SynergyBalance(), params, *args)
    compiled = rollout._rollout_many._cache_size()
    params2, args2 = _episodes(setup, 60.0)
    mjx2 = ht.run_episodes("mjx", setup["mj"], sc.SynergyBalance(), params2, *args2)
    c = ht.run_episodes("mujoco", setup["mj"], sc.SynergyBalance(), params, *args)
    return {"mjx": mjx, "mjx2": mjx2, "c": c, "new_programs": rollout._rollout_many._cache_size() - compiled}


def test_mjx_and_mujoco_c_agree_and_the_controller_compiles_once(engines):
    mjx, c = engines["mjx"], engines["c"]
    assert engines["new_programs"] == 0, "other disturbances of the same shapes reuse the compiled rollout"
    # the calm episode: the same mCoP trace to a fraction of a millimetre
    np.testing.assert_allclose(mjx["observations"][0, :, :2], c["observations"][0, :, :2], atol=5e-4)
    np.testing.assert_allclose(mjx["s"][0], c["s"][0], atol=2e-3)


def test_a_fall_ends_the_episode_and_is_counted(engines):
    for name in ("mjx", "c", "mjx2"):
        out = engines[name]
        assert not out["fell"][0] and out["length"][0] == T, name
        assert out["fell"][1] and out["length"][1] < T, name
    assert engines["mjx2"]["length"][1] <= engines["mjx"]["length"][1]  # the harder push topples it sooner
    assert abs(int(engines["mjx"]["length"][1]) - int(engines["c"]["length"][1])) <= 2


def test_measured_cop_equals_the_pcom_in_a_static_posture(setup):
    mj, syn = setup["mj"], setup["syn"]
    q = np.stack([np.asarray(ks.posture(syn, *s)) for s in ((0.0, 0.0), (0.5, -0.5))])
    n = 125  # 1 s: the start's sway has decayed
    params = ht.batch_params(
        2,
        syn,
        gains=(0.0, 0.0),
        reference=np.zeros((n, 2)),
        program=np.stack([np.broadcast_to(qi, (n, 25)) for qi in q]),
        mask=np.zeros(25),
        s0=np.zeros(2),
        enabled=0.0,
        half_extent=hoap2.SP_HALF,
    )
    out = ht.run_episodes(
        "mujoco",
        mj,
        sc.SynergyBalance(),
        params,
        q,
        np.broadcast_to(syn.origin, (2, 3)),
        np.zeros((2, n, 2)),
        np.zeros((2, n, 3)),
    )
    for i in range(2):
        pcom = np.asarray(ks.pcom(setup["model"], setup["config"].robot, jnp.asarray(q[i]), syn.origin))
        cop = out["observations"][i, -25:, :2].mean(axis=0)
        # within 4 mm: the servos sag under the weight (the pCoM is the commanded posture's)
        np.testing.assert_allclose(cop, pcom, atol=4e-3)
        np.testing.assert_allclose(out["observations"][i, -1, 2], 1.0, atol=0.01)  # the soles carry the weight


def test_model_sizes_sensors_and_scaling():
    mj = hoap2.load()
    lay = hoap2.layout(mj)
    assert len(lay.qpos) == 25 and mj.nu == 27 and mj.nsensor == 8 + 8 + 2
    robot = np.asarray(mj.body_mass)[list(lay.robot_bodies)].sum()
    np.testing.assert_allclose(robot, 7.16, atol=0.01)  # spec §2.11: ≈ 7.16 kg
    big = hoap2.scaled_model(mj, 1.5)
    data = mujoco.MjData(big)
    mujoco.mj_kinematics(big, data)
    small = mujoco.MjData(mj)
    mujoco.mj_kinematics(mj, small)
    sole = lay.left_sole
    np.testing.assert_allclose(
        data.site_xpos[sole] - data.xpos[lay.torso], 1.5 * (small.site_xpos[sole] - small.xpos[lay.torso]), atol=1e-9
    )
    np.testing.assert_allclose(big.body_mass, mj.body_mass)


def test_observation_cop_margin_and_bad_input():
    weight = 70.0
    sens = np.zeros(38)
    pts = np.array(
        [
            [0.0475, 0.0715],
            [0.0475, 0.0065],
            [-0.0475, 0.0715],
            [-0.0475, 0.0065],
            [0.0475, -0.0065],
            [0.0475, -0.0715],
            [-0.0475, -0.0065],
            [-0.0475, -0.0715],
        ]
    )
    sens[8:32] = np.c_[pts, np.zeros(8)].ravel()
    sens[:8] = [10, 10, 10, 10, 10, 10, 10, 0.0]
    sens[34], sens[37] = 0.28, 1.0
    obs = np.asarray(ht.observation(jnp.asarray(sens, jnp.float32), weight))
    expected = (sens[:8] @ pts) / sens[:8].sum()
    np.testing.assert_allclose(obs[:2], expected, atol=1e-6)
    np.testing.assert_allclose(obs[2], 70 / 70, atol=1e-6)
    np.testing.assert_allclose(
        obs[5], min(expected[0] + 0.0475, 0.0475 - expected[0], expected[1] + 0.0715, 0.0715 - expected[1]), atol=1e-6
    )
    assert not bool(ht.fallen(jnp.asarray(obs)))
    sens[37] = np.cos(0.6)  # tilted past 0.5 rad
    assert bool(ht.fallen(ht.observation(jnp.asarray(sens, jnp.float32), weight)))
    mj = hoap2.load()
    with pytest.raises(ValueError, match=r"platform has shape \(5, 3\)"):
        ht.make_task(mj, np.zeros(25), np.zeros(3), np.zeros((5, 3)), np.zeros((5, 3)))
    with pytest.raises(ValueError, match=r"wind has shape \(4, 3\)"):
        ht.make_task(mj, np.zeros(25), np.zeros(3), np.zeros((5, 2)), np.zeros((4, 3)))
    with pytest.raises(ValueError, match="engine='webots'"):
        ht.run_episodes(
            "webots",
            mj,
            sc.SynergyBalance(),
            None,
            np.zeros((1, 25)),
            np.zeros((1, 3)),
            np.zeros((1, 5, 2)),
            np.zeros((1, 5, 3)),
        )
    with pytest.raises(ValueError, match="load=0"):
        hoap2.xml(load=0)
    syn = ks.Synergies(
        q_init=jnp.zeros(25),
        table=jnp.zeros((2, 3, 25)),
        origin=jnp.zeros(3),
        height=jnp.zeros(()),
        residual=jnp.zeros((2, 3)),
        iterations=jnp.zeros((2, 3), jnp.int32),
        entries=1,
    )
    with pytest.raises(ValueError, match=r"gains has shape \(3,\)"):
        ht.batch_params(
            2,
            syn,
            gains=(1.0, 2.0, 3.0),
            reference=np.zeros((5, 2)),
            program=np.zeros((5, 25)),
            mask=np.zeros(25),
            s0=np.zeros(2),
            enabled=1.0,
            half_extent=(0.1, 0.1),
        )


def test_the_committed_asset_is_the_generated_model():
    from pathlib import Path

    path = Path(hoap2.__file__).parent / "assets" / "hoap2.xml"
    assert path.read_text() == hoap2.xml(), "run: python scripts/make_mjcf_assets.py"


def test_surfboard_and_winds():
    tilt = ht.surfboard(jax.random.PRNGKey(0), 2500, amplitude=np.radians(20.0))
    assert tilt.shape == (2500, 2) and np.abs(tilt).max() < np.radians(20.0)
    assert np.abs(np.diff(tilt, axis=0)).max() < 1e-3  # smooth: the 3-pole low-pass
    w = ht.winds(2500)
    t = np.arange(2500) * 0.008
    np.testing.assert_array_equal(w[(t >= 5) & (t < 10)], [[0.0, -5.0, 0.0]] * int(((t >= 5) & (t < 10)).sum()))
    np.testing.assert_array_equal(w[(t >= 15) & (t < 20)][0], [5.0, 5.0, 0.0])
    assert not w[(t < 5) | ((t >= 10) & (t < 15)) | (t >= 20)].any()
