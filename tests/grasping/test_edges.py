"""Edge features (ECVDs) of the grasp scenes: mpjax/grasping/edges.py (spec grasping_cgb_reactive §8.4 item 19)."""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation as NpRotation

from mpjax.grasping import edges as E
from tasks import grasp_scene as gs

BOX = (0.05, 0.035, 0.025)  # the wooden box's half-sizes
TOL = 1e-7  # float32 rounding of centimetre coordinates
CLEAN = E.default_params(pos_std=0.0, dir_std=0.0)  # observe without noise: edge_features
NO_OCCLUSION = E.default_params(pos_std=0.0, dir_std=0.0, occlusion=False)
N_POSES = 4000  # one batch size for ``perturb``: one program
TRACES: list[int] = []


def _observe(seed, model, pose, params):
    TRACES.append(1)
    return E.observe(jax.random.key(seed), model, pose, params)


# one compiled program per function and model shape, shared by the tests (the file is compile-bound:
# seeds rather than keys go in, so that no key is split eagerly)
observe = jax.jit(_observe)
observe_seeds = jax.jit(jax.vmap(_observe, in_axes=(0, None, None, None)))  # one scene, K seeds
observe_scenes = jax.jit(jax.vmap(_observe, in_axes=(0, 0, 0, None)))  # S scenes
place = jax.jit(E.place_primitive)
perturb = jax.jit(jax.vmap(lambda seed, pose: E.perturb_pose(jax.random.key(seed), pose), in_axes=(0, None)))


def _seeds(start, n):
    return np.arange(start, start + n, dtype=np.int32)


@functools.cache
def _scene(name, seed, n_clutter=None):
    scene = gs.make_scene(name, seed=seed, n_clutter=n_clutter)
    return scene, E.scene_model(scene)


@functools.cache
def _paddle_stack():
    """Three cluttered paddle scenes (seed 4 with 3 of the 6 slots placed, seeds 0 and 1), stacked."""
    scenes = [_scene("paddle", 4, 3)[0], _scene("paddle", 0)[0], _scene("paddle", 1)[0]]
    return scenes, E.stack_scenes(scenes)


def features(model, pose, params=CLEAN):
    """The noiseless edge features through ``observe``'s program (σ = 0 is data, not a new program)."""
    return observe(np.int32(0), model, pose, params)


def _one(stacked, s):
    return jax.tree.map(lambda x: np.asarray(x)[s], stacked)


def _padded(template, n=200):
    """The template with padding rows up to n (they must never be visible): one ``place`` program for all."""
    pad = n - template.kind.shape[0]
    return jax.tree.map(lambda x: np.concatenate([x, np.zeros((pad, *x.shape[1:]), x.dtype)]), template)


def place_rows(template, size, pos, rot, cam):
    """``place`` on the padded template; returns the n real rows (and checks the padding is unseen)."""
    n = template.kind.shape[0]
    v, e, vis = (np.asarray(a) for a in place(_padded(template), np.asarray(size, float), pos, rot, np.asarray(cam)))
    assert not vis[n:].any()
    return v[:n], e[:n], vis[:n]


def _rows(template):
    return {k: np.asarray(getattr(template, k)) for k in ("kind", "pos", "tangent", "normals", "param", "sign")}


def _box_edges(pos, tangent, half):
    """{(axis, sign_j, sign_k): sorted coordinates along the axis} of box-edge rows, checking that
    every row lies on its edge with a unit tangent along it."""
    edges: dict[tuple[int, int, int], list[float]] = {}
    for p, t in zip(pos, tangent, strict=True):
        i = int(np.argmax(np.abs(t)))
        np.testing.assert_allclose(np.abs(t), np.eye(3)[i], atol=1e-6)  # unit, along axis i
        j, k = (i + 1) % 3, (i + 2) % 3
        np.testing.assert_allclose(np.abs(p[[j, k]]), np.asarray(half)[[j, k]], atol=1e-6)  # on the edge line
        edges.setdefault((i, int(np.sign(p[j])), int(np.sign(p[k]))), []).append(float(p[i]))
    return {key: np.sort(v) for key, v in edges.items()}


@pytest.mark.parametrize("spacing", [0.01, 0.007])
def test_box_edges_and_cylinder_rims_are_sampled_at_most_spacing_apart_with_unit_tangents(spacing):
    rows = _rows(E.primitive_template(E.BOX, BOX, spacing))
    assert (rows["kind"] == E.FIXED).all()
    edges = _box_edges(rows["pos"], rows["tangent"], BOX)
    assert len(edges) == 12
    for (i, _, _), t in edges.items():
        assert len(t) == math.ceil(round(2 * BOX[i] / spacing, 9))
        assert np.diff(t).max() <= spacing + TOL
        assert t[0] + BOX[i] <= spacing / 2 + TOL and BOX[i] - t[-1] <= spacing / 2 + TOL  # the ends are covered
    # each row's two face normals: unit, ⟂ its edge, and the row lies on both faces
    n = rows["normals"]
    np.testing.assert_allclose(np.linalg.norm(n, axis=-1), 1.0, atol=1e-6)
    np.testing.assert_allclose(np.einsum("ekc,ec->ek", n, rows["tangent"]), 0.0, atol=1e-6)
    np.testing.assert_allclose(np.einsum("ekc,ec->ek", n, rows["pos"]), np.abs(n) @ np.asarray(BOX), atol=1e-6)

    r, h = gs.CAN_RADIUS, gs.CAN_HALF_HEIGHT
    rows = _rows(E.primitive_template(E.CYLINDER, (r, h), spacing))
    rim = rows["kind"] == E.FIXED
    p, t = rows["pos"][rim], rows["tangent"][rim]
    assert rim.sum() == 2 * math.ceil(2 * math.pi * r / spacing)
    for z in (-h, h):
        on = np.isclose(p[:, 2], z)
        assert on.sum() == rim.sum() // 2
        np.testing.assert_allclose(np.linalg.norm(p[on, :2], axis=-1), r, atol=1e-6)
        phi = np.sort(np.arctan2(p[on, 1], p[on, 0]))
        gaps = np.diff(np.concatenate([phi, phi[:1] + 2 * math.pi]))
        assert r * gaps.max() <= spacing + TOL  # along the rim (the chords are shorter)
        radial = p[on] / np.linalg.norm(p[on], axis=-1, keepdims=True)
        np.testing.assert_allclose(np.linalg.norm(t[on], axis=-1), 1.0, atol=1e-6)
        np.testing.assert_allclose(np.einsum("ec,ec->e", t[on], radial), 0.0, atol=1e-6)  # tangent to the circle
        np.testing.assert_allclose(t[on, 2], 0.0, atol=1e-6)


@pytest.mark.parametrize("kind", ["cylinder", "capsule"])
def test_contour_edgels_lie_on_the_outline_seen_from_the_camera(kind):
    """The side's contour lines and a capsule's end arcs: on the surface, where the view ray is
    tangent to it (surface normal ⟂ camera − point), ≤ spacing apart, tangents unit and along
    the outline."""
    r, h, spacing = (0.04, 0.06, 0.01) if kind == "cylinder" else (0.013, 0.05, 0.005)
    gtype = E.CYLINDER if kind == "cylinder" else E.CAPSULE
    template = E.primitive_template(gtype, (r, h), spacing)
    cam = np.array([0.4, -0.3, 0.5])
    v, e, vis = place_rows(template, (r, h, 0.0), np.zeros(3), np.eye(3), cam)
    rows = _rows(template)
    np.testing.assert_allclose(np.linalg.norm(e, axis=-1), 1.0, atol=1e-5)
    line = rows["kind"] == E.LINE
    assert vis[line].all() and line.sum() == 2 * math.ceil(2 * h / spacing)
    normal = v[line] * np.array([1.0, 1.0, 0.0]) / r
    np.testing.assert_allclose(np.linalg.norm(normal, axis=-1), 1.0, atol=1e-5)  # on the side
    np.testing.assert_allclose(np.einsum("ec,ec->e", normal, cam - v[line]), 0.0, atol=1e-5)  # grazing view
    np.testing.assert_allclose(np.abs(e[line, 2]), 1.0, atol=1e-6)
    for side in (-1.0, 1.0):
        z = np.sort(v[line & (rows["sign"] == side)][:, 2])
        assert np.diff(z).max() <= spacing + TOL and z[0] + h <= spacing / 2 + TOL and h - z[-1] <= spacing / 2 + TOL
    if kind == "cylinder":
        return
    arc = rows["kind"] == E.ARC
    for end in (-1.0, 1.0):
        on = arc & (rows["sign"] == end)
        centre = np.array([0.0, 0.0, end * h])
        normal = (v[on] - centre) / r
        np.testing.assert_allclose(np.linalg.norm(normal, axis=-1), 1.0, atol=1e-5)
        np.testing.assert_allclose(np.einsum("ec,ec->e", normal, cam - v[on]), 0.0, atol=1e-5)
        np.testing.assert_allclose(np.einsum("ec,ec->e", e[on], normal), 0.0, atol=1e-5)
        # visible: exactly the outer hemisphere's half of the contour circle, ≤ spacing apart
        np.testing.assert_array_equal(vis[on], end * normal[:, 2] >= -1e-6)
        assert 0 < vis[on].sum() < on.sum()
        pts = v[on][vis[on]]
        chords = np.linalg.norm(np.diff(pts, axis=0), axis=-1)
        assert chords.max() <= spacing
    # the arcs close the outline: their end points meet the lines' ends
    ends = v[line][np.isclose(np.abs(v[line, 2]), h - spacing / 2, atol=1e-6)]
    arc_pts = v[arc & vis]
    nearest = np.linalg.norm(ends[:, None] - arc_pts[None], axis=-1).min(axis=1)
    assert nearest.max() <= spacing


def test_placing_at_a_pose_equals_transforming_the_primitive():
    rot = NpRotation.from_rotvec([0.4, -0.9, 0.3]).as_matrix()
    pos = np.array([0.1, -0.05, 0.2])
    cam = np.array([0.5, -0.5, 0.65])
    for gtype, size in (
        (E.BOX, BOX),
        (E.CYLINDER, (0.05, 0.04, 0)),
        (E.CAPSULE, (0.013, 0.05, 0)),
        (E.SPHERE, (0.02, 0, 0)),
    ):
        template = E.primitive_template(gtype, size)
        v, e, vis = place_rows(template, size, pos, rot, cam)
        v0, e0, vis0 = place_rows(template, size, np.zeros(3), np.eye(3), rot.T @ (cam - pos))
        np.testing.assert_allclose(v, pos + v0 @ rot.T, atol=2e-6)
        np.testing.assert_allclose(e, e0 @ rot.T, atol=2e-6)
        np.testing.assert_array_equal(vis, vis0)
        fixed = np.asarray(template.kind) == E.FIXED
        np.testing.assert_allclose(v[fixed], pos + np.asarray(template.pos)[fixed] @ rot.T, atol=2e-6)
        assert vis.any() and (gtype != E.BOX or not vis.all())


def test_back_face_rule_on_a_box_seen_from_above():
    """Straight above: only the top face's 4 edges. Above, in front and to one side (the default
    camera, +x and −y faces towards it): the 4 top edges, the 3 vertical edges touching a front
    face, the 2 bottom edges of the front faces; not the vertical edge between the back faces
    nor the 2 bottom edges under them."""
    template = E.primitive_template(E.BOX, BOX)
    hz = BOX[2]
    centre = np.array([0.0, 0.0, hz])  # resting on the table
    tan = np.asarray(template.tangent)

    def seen(cam):
        v, _, vis = place_rows(template, BOX, centre, np.eye(3), cam)
        edges = _box_edges(v[vis] - centre, tan[vis], BOX)
        return set(edges), int(vis.sum())

    # edge keys (axis, sign of the next axis, sign of the one after): x-edges by (y, z), y-edges by (z, x),
    # z-edges by (x, y)
    top = {(0, 1, 1), (0, -1, 1), (1, 1, 1), (1, 1, -1)}
    assert seen((0.0, 0.0, 1.0)) == (top, 2 * 10 + 2 * 7)
    assert seen((0.02, -0.01, 0.8)) == (top, 34)  # anywhere over the top face
    vertical = {(2, 1, 1), (2, 1, -1), (2, -1, -1)}  # z-edges at (x, y) = (+, +), (+, −), (−, −)
    bottom = {(0, -1, -1), (1, -1, 1)}  # the x-edge at y = −, z = −; the y-edge at z = −, x = +
    visible, count = seen(E.DEFAULT_CAMERA)
    assert visible == top | vertical | bottom and count == 34 + 3 * 5 + 10 + 7
    hidden = {(2, -1, 1), (0, 1, -1), (1, -1, -1)}  # the (−x, +y) vertical; the bottom edges under +y and −x
    assert len(visible | hidden) == 12 and not visible & hidden


def _geom_rows(model, geom):
    return np.asarray(model.geom_id)[np.asarray(model.owner)] == geom


def test_scene_edgels_sources_parked_slots_and_estimated_pose():
    scenes, stacked = _paddle_stack()
    scene, model = scenes[0], _one(stacked, 0)  # padded to the stack's capacities
    ids, m = scene.ids, scene.mj_model
    out = features(model, model.object_pose0)
    valid, source, geom = (np.asarray(a) for a in (out.valid, out.source, out.geom))
    assert set(geom[source == E.OBJECT]) == set(ids.object_geoms)
    assert set(geom[source == E.SUPPORT]) == set(ids.riser_geoms)
    assert set(geom[source == E.CLUTTER]) == set(ids.clutter_geoms)
    for g in (*ids.object_geoms, *ids.riser_geoms, *ids.clutter_geoms):  # each geom's block: its own count
        count = np.asarray(E.primitive_template(int(m.geom_type[g]), m.geom_size[g]).kind).size
        rows = _geom_rows(model, g)
        assert (rows & np.asarray(model.edgels.present)).sum() == count <= rows.sum()
    for g, on in zip(ids.clutter_geoms, ids.clutter_active, strict=True):
        rows = _geom_rows(model, g)
        if on:
            assert valid[rows].sum() >= 10, g  # every placed item shows edges
        else:
            assert not valid[rows].any()  # parked 10 m under the table: none
    assert sum(ids.clutter_active) == 3 and valid[source == E.OBJECT].sum() > 40

    # object edgels at the given (estimated) pose, the others where they are: an edge moves with
    # the object, a contour moves with the object and the camera together
    shift = np.array([0.01, -0.02, 0.005])
    pose = np.asarray(model.object_pose0)
    moved = features(model, pose + np.r_[shift, 0, 0, 0, 0])
    obj = np.asarray(model.edgels.present) & (source == E.OBJECT)
    fixed = obj & (np.asarray(model.edgels.kind) == E.FIXED)
    delta = np.asarray(moved.positions) - np.asarray(out.positions)
    np.testing.assert_allclose(delta[fixed] - shift, 0.0, atol=1e-6)
    np.testing.assert_allclose(delta[~obj], 0.0, atol=1e-7)
    cam = np.asarray(E.DEFAULT_CAMERA) + shift
    both = features(model, pose + np.r_[shift, 0, 0, 0, 0], E.default_params(camera=cam, pos_std=0.0, dir_std=0.0))
    np.testing.assert_allclose(np.asarray(both.positions)[obj] - np.asarray(out.positions)[obj] - shift, 0.0, atol=1e-6)
    assert (~fixed & obj).sum() > 20 and np.abs(delta[obj & ~fixed] - shift).max() > 1e-4


def _sdf(kind, size, p):
    """Signed distance (N,) of local points p (N, 3) to a box, cylinder or capsule (independent of edges.py)."""
    if kind == mujoco.mjtGeom.mjGEOM_BOX:
        q = np.abs(p) - size
        return np.linalg.norm(np.maximum(q, 0), axis=-1) + np.minimum(q.max(axis=-1), 0)
    if kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
        q = np.stack([np.linalg.norm(p[:, :2], axis=-1) - size[0], np.abs(p[:, 2]) - size[1]], -1)
        return np.linalg.norm(np.maximum(q, 0), axis=-1) + np.minimum(q.max(axis=-1), 0)
    z = np.clip(p[:, 2], -size[1], size[1])
    return np.linalg.norm(p - np.stack([0 * z, 0 * z, z], -1), axis=-1) - size[0]


@pytest.mark.parametrize("name", ["can", "paddle"])
def test_occlusion_matches_dense_sampling_of_the_view_segment(name):
    """Occluded ⇔ the segment from the edgel towards the camera enters another geom. Reference:
    the segment sampled every 1 mm against signed distances of the geoms at MuJoCo's own world
    poses (mj_forward at qpos0). A signed distance changes by ≤ 1 mm per mm, so a sampled minimum
    below −0.5 mm means the segment enters a geom and one above +1 mm that it passes ≥ 0.5 mm clear
    of all; cases in between (grazing) are left out."""
    if name == "can":
        scene, model = _scene("can", 1)
    else:
        scenes, stacked = _paddle_stack()
        scene, model = scenes[0], _one(stacked, 0)
    m, ids = scene.mj_model, scene.ids
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    seen = np.asarray(features(model, model.object_pose0, NO_OCCLUSION).valid)
    out = features(model, model.object_pose0)
    v, valid, geom = np.asarray(out.positions), np.asarray(out.valid), np.asarray(out.geom)
    cam = np.asarray(E.DEFAULT_CAMERA)
    active = dict(zip(ids.clutter_geoms, ids.clutter_active, strict=True))
    occluders = [g for g in (*ids.object_geoms, *ids.riser_geoms, *ids.clutter_geoms) if active.get(g, True)]
    t = np.arange(E.OCCLUSION_MARGIN + 1e-3, 0.25, 1e-3)  # beyond 0.25 m the segment is above every geom
    rows = np.flatnonzero(seen)
    u = (cam - v[rows]) / np.linalg.norm(cam - v[rows], axis=-1, keepdims=True)
    pts = (v[rows, None, :] + t[None, :, None] * u[:, None, :]).reshape(-1, 3)  # (rows · T, 3)
    depth = np.full(len(v), np.inf)
    for g in occluders:
        local = (pts - d.geom_xpos[g]) @ d.geom_xmat[g].reshape(3, 3)
        sd = _sdf(int(m.geom_type[g]), m.geom_size[g], local).reshape(len(rows), len(t)).min(axis=1)
        depth[rows] = np.minimum(depth[rows], np.where(geom[rows] == g, np.inf, sd))  # not its own geom
    hidden, clear = seen & (depth < -5e-4), seen & (depth > 1e-3)
    assert hidden.sum() >= 10 and clear.sum() > 200
    assert not valid[hidden].any() and valid[clear].all()
    assert (seen & ~hidden & ~clear).sum() <= 0.05 * seen.sum()  # few grazing cases
    assert not (valid & ~seen).any()


def test_noise_has_the_requested_std_and_keeps_the_visible_set():
    _, model = _scene("paddle", 4, 3)
    params = E.default_params(pos_std=0.0025, dir_std=math.radians(3.0))
    noisy = observe_seeds(_seeds(100, 40), model, model.object_pose0, params)
    clean = observe_seeds(_seeds(100, 40), model, model.object_pose0, CLEAN)
    assert all((np.asarray(x) == np.asarray(x)[:1]).all() for x in (clean.positions, clean.directions))
    clean = jax.tree.map(lambda x: np.asarray(x)[0], clean)
    assert (np.asarray(noisy.valid) == np.asarray(clean.valid)[None]).all()
    ok = np.broadcast_to(np.asarray(clean.valid), noisy.valid.shape)
    dv = (np.asarray(noisy.positions) - np.asarray(clean.positions)[None])[ok]  # (N, 3)
    n = dv.shape[0]
    assert n > 10_000
    # std error of a std ≈ σ/√(2N) < 0.4 %: a 5 % band is > 12 standard errors wide
    np.testing.assert_allclose(dv.std(axis=0), 0.0025, rtol=0.05)
    assert np.abs(dv.mean(axis=0)).max() < 6 * 0.0025 / math.sqrt(n)
    e1 = np.asarray(noisy.directions)[ok].astype(np.float64)
    e0 = np.broadcast_to(np.asarray(clean.directions)[None], noisy.directions.shape)[ok].astype(np.float64)
    np.testing.assert_allclose(np.linalg.norm(e1, axis=-1), 1.0, atol=1e-5)
    theta = np.arctan2(np.linalg.norm(np.cross(e0, e1), axis=-1), np.einsum("ec,ec->e", e0, e1))
    # θ²/σ² ~ χ²₂: mean 2, relative std error of the mean 1/√N < 1 %
    assert np.mean(theta**2) / 2 == pytest.approx(math.radians(3.0) ** 2, rel=0.06)

    # the pose estimate's noise (§8.3 item 16), about the true pose
    pose = model.object_pose0
    est = np.asarray(perturb(_seeds(0, N_POSES), pose), np.float64)
    np.testing.assert_allclose((est[:, :3] - np.asarray(pose[:3])).std(axis=0), E.POSE_POS_STD, rtol=0.06)
    np.testing.assert_allclose(np.linalg.norm(est[:, 3:], axis=-1), 1.0, atol=1e-5)
    true = NpRotation.from_quat(np.asarray(pose[3:]), scalar_first=True)
    omega = (NpRotation.from_quat(est[:, 3:], scalar_first=True) * true.inv()).as_rotvec()
    np.testing.assert_allclose(omega.std(axis=0), E.POSE_ROT_STD, rtol=0.06)


def test_vmap_over_scenes_equals_a_loop_and_padding_changes_nothing():
    _, stacked = _paddle_stack()
    seeds = _seeds(5, 3)
    poses = np.asarray(perturb(_seeds(N_POSES, N_POSES), stacked.object_pose0[0]))[:3]  # estimates
    params = E.default_params()
    batch = observe_scenes(seeds, stacked, poses, params)
    for s in range(3):
        single = observe(seeds[s], _one(stacked, s), poses[s], params)
        for field in ("positions", "directions", "valid", "source", "geom"):
            np.testing.assert_allclose(getattr(batch, field)[s], getattr(single, field), atol=1e-6, rtol=0)
    assert len(set(np.asarray(batch.valid).sum(axis=1).tolist())) > 1  # three different scenes
    # the padded model sees what the scene's own, unpadded one sees
    own = _scene("paddle", 4, 3)[1]
    a = features(_one(stacked, 0), poses[0])
    b = jax.tree.map(lambda x: np.asarray(x)[0], observe_seeds(_seeds(0, 40), own, poses[0], CLEAN))
    assert own.owner.shape[0] < stacked.owner.shape[1] and np.asarray(a.valid).sum() == np.asarray(b.valid).sum() > 100
    for field in ("positions", "directions"):
        x, y = np.asarray(getattr(a, field)), np.asarray(getattr(b, field))
        np.testing.assert_array_equal(x[np.asarray(a.valid)], y[np.asarray(b.valid)])


def test_jit_compiles_once_for_different_seeds_poses_and_noise():
    _, model = _scene("paddle", 4, 3)
    pose = np.asarray(model.object_pose0)
    observe_seeds(_seeds(0, 40), model, pose, E.default_params())
    before = len(TRACES)
    outs = [
        observe_seeds(
            _seeds(40 * seed, 40),
            model,
            pose + np.r_[0.001 * seed, 0, 0, 0, 0, 0, 0],
            E.default_params(camera=(0.5, -0.4 - 0.01 * seed, 0.6), pos_std=0.001 * (seed + 1)),
        )
        for seed in range(1, 4)
    ]
    assert len(TRACES) == before  # no retrace: seeds, poses, the camera and the noise are data
    assert not np.allclose(outs[0].positions, outs[1].positions)


def test_bad_input_raises_value_error():
    scene, model = _scene("box", 0)
    for bad in (0, -0.01, 0.0, float("nan"), float("inf"), "1cm", True, None):
        with pytest.raises(ValueError, match=rf"spacing={bad!r}: allowed is a finite number > 0"):
            E.primitive_template(E.BOX, BOX, bad)
        with pytest.raises(ValueError, match=rf"spacing={bad!r}: allowed is a finite number > 0"):
            E.scene_model(scene, spacing=bad)
    with pytest.raises(ValueError, match=r"spacing=-1: allowed"):
        E.stack_scenes([scene], spacing=-1)
    for bad in (0, 4, 7, True):
        with pytest.raises(ValueError, match=rf"geom_type={bad!r}: allowed are the mjtGeom codes 2 \(sphere\)"):
            E.primitive_template(bad, BOX)
    with pytest.raises(ValueError, match=r"size=\(0\.05, -0\.01\) for a cylinder: allowed are 2 finite positive"):
        E.primitive_template(E.CYLINDER, (0.05, -0.01))
    for name in ("pos_std", "dir_std", "occlusion_margin"):
        for bad in (-0.001, float("nan"), float("inf")):
            with pytest.raises(ValueError, match=rf"{name}={bad!r} must be a finite number in \[0\.0, inf\]"):
                E.default_params(**{name: bad})
    with pytest.raises(ValueError, match=r"camera=\(0\.0, 1\.0\): allowed is a finite position of shape \(3,\)"):
        E.default_params(camera=(0.0, 1.0))
    pose = model.object_pose0
    with pytest.raises(ValueError, match=r"params\.pos_std=-1\.0: allowed is a finite number ≥ 0"):
        E.observe(jax.random.key(0), model, pose, E.default_params().replace(pos_std=jnp.asarray(-1.0)))
    with pytest.raises(ValueError, match=r"params\.dir_std has shape \(2,\): allowed is shape \(\)"):
        E.edge_features(model, pose, E.default_params().replace(dir_std=jnp.zeros(2)))
    with pytest.raises(ValueError, match=r"params\.occlusion has shape \(3,\): allowed is shape \(\)"):
        E.edge_features(model, pose, E.default_params().replace(occlusion=jnp.ones(3, bool)))
    for bad in (pose[:6], pose.reshape(7, 1), jnp.zeros((2, 7))):
        with pytest.raises(ValueError, match=rf"object_pose has shape \({bad.shape[0]},.*allowed is shape \(7,\)"):
            E.observe(jax.random.key(0), model, bad)
    with pytest.raises(ValueError, match=r"rot has shape \(3,\): allowed is shape \(3, 3\)"):
        E.place_primitive(E.primitive_template(E.BOX, BOX), BOX, np.zeros(3), np.zeros(3), np.ones(3))
    with pytest.raises(ValueError, match=r"scene=object: allowed is a GraspScene"):
        E.scene_model(object())
    with pytest.raises(ValueError, match=r"capacity=\[1\]: allowed are 7 integers ≥ the geoms' counts \[88"):
        E.scene_model(scene, capacity=[1])
    with pytest.raises(ValueError, match=r"scenes\[1\] has geoms .*allowed is the structure of scenes\[0\]"):
        E.stack_scenes([scene, _scene("can", 1)[0]])
    with pytest.raises(ValueError, match=r"scenes=\[\]: allowed is a non-empty sequence"):
        E.stack_scenes([])
    with pytest.raises(ValueError, match=r"model has a leading axis of size 3: allowed is one scene"):
        E.edge_features(_paddle_stack()[1], pose)
    with pytest.raises(ValueError, match=r"rot_std=-0\.1: allowed is a finite number ≥ 0"):
        E.perturb_pose(jax.random.key(0), pose, rot_std=-0.1)
    with pytest.raises(ValueError, match=r"pose has shape \(3,\): allowed is shape \(7,\)"):
        E.perturb_pose(jax.random.key(0), pose[:3])
