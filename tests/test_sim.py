"""MJX backend: cross-validation against the analytic models and MuJoCo C, pushes,
contacts, domain randomisation, assets, errors."""

import json
import os
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mpjax import policies, sim
from mpjax import rollout as ro
from mpjax.cli import DEMO_QUICK
from mpjax.host import study
from tasks import mjx_tasks, registry
from tests import mjx_crosscheck

ROOT = Path(__file__).resolve().parents[1]
MIRRORED = mjx_crosscheck.MIRRORED
BOX_ON_PLANE = """<mujoco><option timestep="0.005"/>
  <worldbody><geom name="floor" type="plane" size="5 5 0.1"/>
    <body name="box" pos="0 0 0.3"><freejoint/><geom name="box" type="box" size="0.1 0.1 0.1" mass="2"/></body>
  </worldbody></mujoco>"""


def test_float64_cross_validation_in_its_own_process():
    """MJX vs the analytic models, vs MuJoCo C, and the push jump, all in float64.

    They run in a subprocess with JAX_ENABLE_X64=1: switching x64 on and off inside one
    process makes jax reuse an MJX sub-computation lowered for the other precision.
    """
    path = os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH", "")) if p)
    env = {**os.environ, "JAX_ENABLE_X64": "1", "JAX_PLATFORMS": "cpu", "PYTHONPATH": path}
    proc = subprocess.run(
        [sys.executable, "-m", "tests.mjx_crosscheck"], cwd=ROOT, env=env, capture_output=True, text=True, timeout=600
    )
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-4000:]
    errors = json.loads(proc.stdout.strip().splitlines()[-1])
    for name in MIRRORED:
        assert errors[f"{name} reset"] < 1e-9, errors  # the balancers' push: MJX's own velocity jump
        assert errors[f"{name} 1s"] < 1e-3, errors  # the bound
        assert errors[f"{name} 1s"] < 1e-6, errors  # same equations, same RK4 steps
    assert errors["mujoco-c rollout"] < 1e-8, errors
    assert errors["push mjx vs analytic"] < 1e-10 and errors["push mjx vs mujoco-c"] < 1e-10, errors
    # the planner's model on MJX (MirrorTask.dynamics) and its autodiff Jacobians
    assert max(errors[f"dynamics {n}"] for n in ("next", "dx", "du")) < 1e-10, errors


def test_contacts_touching_geoms_and_forces():
    import mujoco

    task = sim.make_mjx_task(BOX_ON_PLANE, name="box", horizon=10, frame_skip=200)

    @jax.jit
    def settle(key):
        data = task.physics(task.reset(key).data, jnp.zeros((0,)))  # 200 physics steps: the box lands
        return sim.contacts(task.model, data), sim.geoms_touch(task.model, data, 0, 1)

    found, touching = settle(jax.random.PRNGKey(0))
    assert bool(touching) and bool(found["active"].any())
    assert float(found["force"][:, 0].sum()) == pytest.approx(2 * 9.81, rel=1e-3)
    mj_model = sim.load_mjcf(BOX_ON_PLANE)
    d = mujoco.MjData(mj_model)
    for _ in range(200):
        mujoco.mj_step(mj_model, d)
    normal = 0.0
    f = np.zeros(6)
    for i in range(d.ncon):
        mujoco.mj_contactForce(mj_model, d, i, f)
        normal += f[0]
    assert float(found["force"][:, 0].sum()) == pytest.approx(normal, rel=1e-3)


@pytest.mark.xdist_group("demo")  # on the demo's worker: its compiled program of the task is the reference
def test_domain_randomisation_batches_only_the_fields_asked():
    """Episode i of a rollout batched over models is the episode of the task with model i.

    The references run through the demo's compiled program of the task (``study.compile_full_rollout``,
    shared with tests/test_demo.py and tests/test_tasks.py, which also check that program's
    trajectories: shapes, the compact [qpos, qvel] states, finite returns), so this test
    compiles one MJX program, the batched one.
    """
    task = registry.make("pendulum-swingup-mjx")
    n = DEMO_QUICK["mjx_episodes"]
    masses = jnp.asarray(task.model.body_mass)[None, :] * jnp.linspace(0.7, 1.3, n)[:, None]
    batched, axes = task.randomized({"body_mass": masses})
    batched_leaves = [a for a in jax.tree.leaves(axes, is_leaf=lambda x: x is None) if a == 0]
    assert len(batched_leaves) == 1
    keys = jax.random.split(jax.random.PRNGKey(0), n)
    low, _ = study.study_policy("random", task)[1]
    params = (jnp.full_like(low, 2.0), jnp.full_like(low, 2.0))  # U[2, 2]: the constant torque 2
    out = ro.rollout_batch(keys, batched, policies.uniform_random, params, task_axes=axes, mesh=None)
    reference, _ = study.compile_full_rollout(keys, task, params)
    for i in range(n):
        single = reference(keys, task.replace(model=task.model.replace(body_mass=masses[i])), params)
        np.testing.assert_allclose(out.states.x[i], single.states.x[i], rtol=1e-5, atol=1e-5)
    assert not np.allclose(out.states.x[0], out.states.x[1])
    with pytest.raises(ValueError, match="no field 'body_weight'"):
        task.randomized({"body_weight": masses})
    with pytest.raises(ValueError, match="must have shape"):
        task.randomized({"body_mass": masses[:, :1]})


def test_assets_are_the_generated_defaults():
    for name in MIRRORED:
        entry = registry.entry(f"{name}-mjx")
        assert entry.asset.read_text() == entry.mjcf(), f"{entry.asset} is stale: run scripts/make_mjcf_assets.py"
        sim.load_mjcf(entry.asset)  # loads from the file, too


def test_observation_choices():
    xml = BOX_ON_PLANE.replace('mass="2"/>', 'mass="2"/><site name="corner" pos="0.1 0.1 0.1"/>').replace(
        "</worldbody>", '</worldbody><sensor><framepos objtype="site" objname="corner"/></sensor>'
    )
    task = sim.make_mjx_task(xml, observe=("qpos", "qvel", "sensordata", "site_xpos"))
    state = jax.eval_shape(task.reset, jax.random.PRNGKey(0))
    assert jax.eval_shape(task.observe, state).shape == (7 + 6 + 3 + 3,)
    assert task.spec.obs_dim == 19 and task.spec.action_dim == 0 and task.spec.backend == "mjx"


def test_bad_input(tmp_path):
    with pytest.raises(FileNotFoundError, match="nowhere.xml"):
        sim.load_mjcf(tmp_path / "nowhere.xml")
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><body><joint type='spin'/></body></worldbody></mujoco>")
    with pytest.raises(ValueError, match=r"bad.xml.*"):
        sim.load_mjcf(bad)
    with pytest.raises(ValueError, match="invalid MJCF XML string"):
        sim.load_mjcf("<mujoco><worldbody><geom type='nothing'/></worldbody></mujoco>")
    task = registry.make("balance-4link-mjx")
    state = jax.eval_shape(task.reset, jax.random.PRNGKey(0))  # traced only: the check is at trace time
    with pytest.raises(ValueError, match=r"shape \(4,\) \(the model's nu\); got \(3,\)"):
        jax.eval_shape(task.step, jax.random.PRNGKey(0), state, jnp.zeros(3))
    with pytest.raises(ValueError, match="batching='scan' is not known; allowed: auto, vmap, map"):
        task.linearize(jnp.zeros((2, 8)), jnp.zeros((2, 4)), batching="scan")
    with pytest.raises(ValueError, match="frame_skip=0"):
        sim.make_mjx_task(BOX_ON_PLANE, frame_skip=0)
    with pytest.raises(ValueError, match="observe="):
        sim.make_mjx_task(BOX_ON_PLANE, observe=("qacc",))


def test_generated_mjcf_follows_parameter_overrides():
    entry = registry.entry("balance-2link-mjx")
    heavy = entry.build(**{"chain.mass": [40.0, 30.0]})
    np.testing.assert_allclose(np.asarray(heavy.model.body_mass)[1:], [40.0, 30.0])
    assert mjx_tasks.ASSETS.is_dir()
