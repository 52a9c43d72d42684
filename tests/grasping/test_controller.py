"""The reactive grasp controller (mpjax.grasping.controller) on the MJX grasp task (tasks.grasp_task).

One compiled rollout serves the MJX tests: five attempts over two cluttered box scenes (a designed
grasp, the same grasp 10 cm to the side, the designed grasp's counterfactual, the designed grasp in
the other scene, and the 10 cm one again with a NaN detractor gain, so the others run beside a
member that turns non-finite), run twice with the same program: once as is, once with every
detractor gain NaN (every attempt ends at its first step, so the second call costs ~2 s and shows
that new attempts in the same scenes reuse the program). That a non-finite member leaves the
others' episodes bit for bit unchanged is tests/test_rollout.py's (the batched rollout is the
same code for every backend).
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mpjax import rollout
from mpjax.grasping import controller as C
from mpjax.grasping import edges, reactive
from mpjax.primitives import dmp
from tasks import grasp_scene, grasp_task

pytestmark = pytest.mark.xdist_group("mjx-grasp")


@pytest.fixture(scope="module")
def box():
    scenes = [grasp_scene.make_scene("box", seed=s) for s in (0, 1)]
    config = grasp_task.controller_config(scenes[0])
    which = np.array([0, 0, 0, 1, 0])
    task, task_axes, scene_edgels = grasp_task.scene_batch(scenes, config, which)
    # no noise: the test grasps must not depend on a lucky draw (the noise has tests of its own)
    params, task = grasp_task.noise_free(grasp_task.default_params(config), task)
    policy = C.ReactiveGrasp(config)
    p, r = grasp_task.designed_grasp("box", 0)
    away = p + np.array([0.0, 0.10, 0.0])
    pos = np.stack([p, away, p, p, away])
    rot = np.stack([r] * 5)
    flags = np.array([1.0, 1.0, 0.0, 1.0, 1.0])
    keys = jax.random.split(jax.random.PRNGKey(3), 5)
    keys = keys.at[2].set(keys[0]).at[4].set(keys[1])  # the counterfactual shares attempt 0's key, 4 is 1
    batch = grasp_task.attempts(scene_edgels, pos, rot, flags)
    # attempt 4's detractor gain is NaN: its commands, then its physics go non-finite
    batch = dataclasses.replace(batch, reactive=batch.reactive.at[4].set(jnp.nan))
    out, traj = grasp_task.run(keys, task, policy, params, batch, task_axes=task_axes)
    compiled = rollout._rollout_many._cache_size()
    bad = dataclasses.replace(batch, reactive=batch.reactive * jnp.nan)
    out_bad, traj_bad = grasp_task.run(keys, task, policy, params, bad, task_axes=task_axes)
    return {
        "config": config,
        "out": out,
        "traj": traj,
        "out_bad": out_bad,
        "traj_bad": traj_bad,
        "new_programs": rollout._rollout_many._cache_size() - compiled,
    }


def test_a_designed_box_grasp_lifts_the_box_and_one_10_cm_away_gets_nothing(box):
    out = box["out"]
    assert bool(out.finished[0]) and bool(out.success[0])
    assert float(out.reward[0]) > 0.5
    assert float(out.rise[0]) > 0.05 and int(out.fingers_on_object[0]) >= 2
    assert float(out.reward[1]) == 0.0 and not bool(out.success[1])
    assert bool(jnp.all(out.feasible[:4]))
    assert not bool(out.object_contact[0])  # the fingers did not touch the box before closing
    assert bool(jnp.any(out.used_line[0]))  # some preshape came from the box's edges


def test_the_counterfactual_keeps_the_demonstrated_preshape(box):
    out = box["out"]
    demo_goal = np.asarray(grasp_task.demonstration(box["config"]).goal[3:])
    assert np.allclose(np.asarray(out.preshape[2]), demo_goal)
    assert not bool(jnp.any(out.used_line[2]))
    # same key, same placement: the reactive and counterfactual attempts start alike
    ps = box["traj"].policy_state
    assert float(ps.object_z0[0]) == float(ps.object_z0[2])


def test_one_compiled_program_serves_a_batch_of_scenes_and_a_nan_attempt_stays_alone(box):
    out, traj, bad, traj_bad = box["out"], box["traj"], box["out_bad"], box["traj_bad"]
    # attempt 4 (attempt 1 with a NaN gain) ends non-finite at its first step; its clean twin and
    # the others run to the end beside it (and pass the tests above)
    assert bool(traj.nonfinite[4]) and not bool(jnp.any(traj.nonfinite[:4]))
    assert int(traj.length[4]) == 1 and bool(jnp.all(traj.length[:4] == traj.length[0]))
    assert float(out.reward[4]) == 0.0 and not bool(out.finished[4]) and bool(out.finished[1])
    assert bool(jnp.isfinite(out.reward[3]))
    # every gain NaN: every attempt flagged, nothing rewarded, and no new program
    assert bool(jnp.all(traj_bad.nonfinite)) and bool(jnp.all(bad.reward == 0.0)) and not bool(jnp.any(bad.finished))
    assert box["new_programs"] == 0  # new attempts in the same scenes: no new program


# -- no MJX below -------------------------------------------------------------------------------


def test_euler_angles_round_trip_and_follow_the_previous_command():
    rng = np.random.default_rng(0)
    for _ in range(20):
        e = jnp.asarray([rng.uniform(-math.pi, math.pi), rng.uniform(-1.4, 1.4), rng.uniform(-math.pi, math.pi)])
        r = C.euler_to_matrix(e)
        assert np.allclose(np.asarray(r @ r.T), np.eye(3), atol=1e-5)
        assert np.allclose(np.asarray(C.euler_to_matrix(C.matrix_to_euler(r))), np.asarray(r), atol=1e-5)
    near = jnp.asarray([3.1, 0.0, 0.0])
    turned = C.matrix_to_euler(C.euler_to_matrix(jnp.asarray([-3.1, 0.0, 0.0])), near=near)
    assert float(turned[0]) == pytest.approx(2 * math.pi - 3.1, abs=1e-4)  # no jump of 2π


def test_feasibility_and_the_scene_config():
    scene = grasp_scene.make_scene("box", seed=0)
    config = grasp_task.controller_config(scene)
    policy = C.ReactiveGrasp(config)
    eye = jnp.eye(3)
    assert bool(policy.feasible(jnp.asarray([0.0, 0.0, 0.2]), eye))
    assert not bool(policy.feasible(jnp.asarray([0.0, 0.0, 0.7]), eye))  # above the base's z range
    assert not bool(policy.feasible(jnp.asarray([0.0, 0.0, 0.2]), C.euler_to_matrix(jnp.asarray([0.0, 1.56, 0.0]))))
    assert not bool(policy.feasible(jnp.asarray([jnp.nan, 0.0, 0.2]), eye))  # a NaN grasp is not executed
    assert config.horizon * config.dt >= config.duration
    task = grasp_task.make_task(scene, config)
    assert task.dt == pytest.approx(config.dt) and task.action_dim == config.actuators.nu


def test_the_finger_frames_put_the_preshape_tip_where_mujoco_puts_it():
    import mujoco

    scene = grasp_scene.make_scene("box", seed=0, n_clutter=0)
    config = grasp_task.controller_config(scene)
    policy = C.ReactiveGrasp(config)
    m, ids = scene.mj_model, scene.ids
    d = mujoco.MjData(m)
    flex = 0.9
    d.qpos[list(ids.flex_qpos)] = flex
    d.qpos[list(ids.distal_qpos)] = flex / 3
    mujoco.mj_forward(m, d)
    pos = np.asarray(d.qpos[list(ids.hand_qpos[:3])])
    origins, frames = policy._finger_frames(jnp.asarray(pos), jnp.eye(3))
    tip_f = config.finger.tip(jnp.asarray(flex))  # (x_f, y_f)
    for k in range(3):
        expect = np.asarray(origins[k] + frames[k][:, 0] * tip_f[0] + frames[k][:, 1] * tip_f[1])
        assert np.allclose(expect, d.site_xpos[ids.tip_sites[k]], atol=1e-6)


def test_the_committed_demonstration_is_the_generators_and_the_dmp_reaches_its_goal_with_detractors():
    demo = grasp_task.load_demonstration()
    assert np.allclose(demo, grasp_task.synthetic_demonstration(), atol=1e-7)
    scene = grasp_scene.make_scene("box", seed=0, n_clutter=0)
    config = grasp_task.controller_config(scene)
    params = grasp_task.default_params(config)
    cfg = config.dmp
    goal = jnp.asarray([0.0, 0.0, 0.0, 1.0, 1.0, 1.0])
    y0 = jnp.asarray([0.3, -0.1, 0.05, 0.3, 0.3, 0.3])
    amp = reactive.robust_amplitude(goal, y0, params.demo.goal, params.demo.y0, config.eta)
    p = dataclasses.replace(params.demo, y0=y0, goal=goal, amplitude=amp, yd0=jnp.zeros(6), tau=jnp.asarray(config.tau))
    v = jnp.asarray([[0.15, -0.05, 0.05]])  # one edge near the path
    e = jnp.asarray([[0.0, 0.0, 1.0]])

    def path(on):
        def body(state, _):
            x = dmp.phase(cfg, config.tau, state.t)
            push = reactive.reach_detractor(state.y[:3], v, e, jnp.ones(1, bool), params.detractor, jnp.eye(3))
            s_h = reactive.strength(cfg, params.reach_strength, x)
            return dmp.step(cfg, p, state, on * jnp.concatenate([s_h * push, jnp.zeros(3)])), state.y

        steps = round((config.tau + 3.0) / config.dt)
        return jax.lax.scan(body, dmp.initial_state(cfg, p), None, length=steps)

    (_, free_path), (pushed, pushed_path) = path(0.0), path(1.0)
    assert float(jnp.max(jnp.abs(pushed_path - free_path))) > 5e-3  # the detractor deflects the reach
    assert np.allclose(np.asarray(pushed.y), np.asarray(goal), atol=2e-3)  # and the goal is still reached


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda: grasp_task.designed_grasp("cup"), "object"),
        (lambda: grasp_task.designed_grasp("box", 7), "index"),
        (lambda: grasp_task.controller_config(grasp_scene.make_scene("box", seed=0), eta=1.5), "eta"),
        (lambda: grasp_task.controller_config(grasp_scene.make_scene("box", seed=0), tau=-1.0), "tau"),
        (lambda: grasp_task.attempts(None, np.zeros((2, 3)), np.zeros((3, 3, 3))), "positions"),
        (lambda: grasp_task.scene_batch([], None, [0]), "scenes"),
        (lambda: grasp_task.scene_batch([grasp_scene.make_scene("box", seed=0)], None, [1]), "which"),
        (lambda: grasp_task.load_demonstration(grasp_task.DEMO_PATH.with_name("missing.csv")), "path"),
    ],
)
def test_bad_input_raises_value_error_naming_the_argument(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_edges_reach_the_controller_state_shapes():
    scene = grasp_scene.make_scene("box", seed=0, n_clutter=0)
    se = edges.scene_model(scene)
    batch = grasp_task.attempts(se, np.zeros((2, 3)), np.stack([np.eye(3)] * 2))
    assert batch.scene.owner.shape == (2, se.owner.shape[0]) and batch.reactive.shape == (2,)


def test_perturbed_grasps_scatter_around_the_designed_ones():
    pos, rot, which = grasp_task.perturbed_grasps(0, "can", 50)
    assert pos.shape == (50, 3) and rot.shape == (50, 3, 3) and set(which) <= {0, 1}
    assert np.allclose(np.einsum("nij,nkj->nik", rot, rot), np.eye(3), atol=1e-9)
    designed = np.stack([grasp_task.designed_grasp("can", int(k))[0] for k in which])
    assert 0.005 < float(np.std(pos - designed)) < 0.015  # the 1 cm spread
    with pytest.raises(ValueError, match="n="):
        grasp_task.perturbed_grasps(0, "can", 0)


def test_fig10_preshape_cases_adapt_the_flex():
    from tasks.experiments import grasp_clutter

    scene = grasp_scene.make_scene("box", seed=0, n_clutter=0)
    study = grasp_clutter.preshape_study(grasp_task.controller_config(scene))
    cases = study["cases"]
    assert set(cases) == {"A flat", "B slanted", "C handle", "D arched handle", "E knob", "F extreme point"}
    assert cases["B slanted"]["used_line"] and cases["F extreme point"]["used_line"]
    assert study["flex_range"] > 0.3  # different geometries, different preshapes
    # the extreme point is hooked with a nearly stretched finger, the flat face with a bent one
    assert cases["F extreme point"]["flex"] < cases["A flat"]["flex"]
    assert cases["F extreme point"]["tip_to_surface"] < 0.02


def test_grasp_learning_box_actions_and_convergence_trials():
    from tasks.experiments import grasp_learning as L

    low, high = L._box("box")
    p, r = grasp_task.designed_grasp("box", 1)
    act = L._actions(p[None], r[None], grasp_task.designed_grasp("box", 0)[1], low, high)
    assert act.shape == (1, 6) and np.all(act >= low) and np.all(act <= high)
    assert abs(float(act[0, 5])) == pytest.approx(math.pi / 2, abs=1e-4)  # the yaw of the second grasp
    flags = np.array([[False, True, True], [False, False, False]])
    np.testing.assert_array_equal(L._first(flags), [2, 4])  # a run that never converges counts as T + 1
    data = {
        "objects": {k: {"converge_trial_mean": v} for k, v in (("box", 10.0), ("can", 12.0), ("paddle", 30.0))},
        "all": {"runs": 6, "demo_reward": 0.2, "converged_share": 1.0},
    }
    claims = {c.id: c.passed for c in L.evaluate(L.CLAIMS, data)}
    assert all(claims.values())
