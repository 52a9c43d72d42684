"""Pictures of rollouts (mpjax.host.render) and of grasp attempts (tasks.grasp_render,
``mpjax render``): frames and a GIF where an OpenGL backend exists (skipped otherwise), the HTML
view always, and the one-line errors. No MJX rollout is compiled here: the grasp tests feed a
few hand-made poses of the box scene to ``render_grasp(attempts=...)``."""

from __future__ import annotations

import base64
import json
import re
import shutil
import zlib

import mujoco
import numpy as np
import pytest
from PIL import Image

from mpjax import cli
from mpjax.host import render
from tasks import grasp_render, grasp_scene

TINY = """<mujoco>
  <worldbody>
    <light pos="0 0 2"/>
    <geom type="plane" size="1 1 0.1" rgba="0.8 0.8 0.8 1"/>
    <body name="cube" pos="0 0 0.2">
      <freejoint/>
      <geom type="box" size="0.1 0.1 0.1" rgba="1 0 0 1"/>
      <geom name="ghost" type="sphere" size="0.05" pos="0.1 0 0" rgba="0 0 0 0"/>
    </body>
  </worldbody>
</mujoco>"""


@pytest.fixture(scope="module")
def tiny():
    model = mujoco.MjModel.from_xml_string(TINY)
    qpos = np.repeat(model.qpos0[None], 3, axis=0)
    qpos[:, 0] = [-0.3, 0.0, 0.3]  # the cube slides along x
    return model, qpos


@pytest.fixture(scope="module")
def gl():
    backend = render.gl_available()
    if backend is None:
        pytest.skip("no OpenGL backend (EGL, OSMesa, GLFW) can render offscreen here")
    return backend


def _view(path):
    """The system JSON inside a brax HTML page."""
    b64 = re.search(r'var system = "([^"]+)"', path.read_text()).group(1)
    return json.loads(zlib.decompress(base64.b64decode(b64)))


def test_frames_and_a_gif_of_a_moving_cube(tiny, gl, tmp_path):
    model, qpos = tiny
    cam = render.Camera(lookat=(0, 0, 0.2), distance=1.5, azimuth=90, elevation=-20)
    frames = render.render_frames(model, qpos, width=64, height=48, camera=cam, backend=gl)
    assert frames.shape == (3, 48, 64, 3) and frames.dtype == np.uint8
    red = (frames[..., 0] > 150) & (frames[..., 1] < 80)
    assert red.any(axis=(1, 2)).all()  # the cube is in every frame
    cols = [np.nonzero(r.any(axis=0))[0].mean() for r in red]
    assert cols[0] < cols[1] < cols[2]  # and moves to the right (+x, seen along +y)
    assert model.vis.global_.offwidth == 640  # larger frames use a copy of the model
    assert render.render_frames(model, qpos[:1], width=700, height=48, backend=gl).shape == (1, 48, 700, 3)
    path = render.write_video(tmp_path / "cube.gif", render.label_frames(frames, "cube"), fps=10)
    assert path.stat().st_size > 0
    with Image.open(path) as gif:
        assert (gif.n_frames, gif.size, gif.info["duration"]) == (3, (64, 48), 100)


def test_the_html_view_holds_every_pose_and_no_invisible_geom(tiny, tmp_path):
    model, qpos = tiny
    path = render.write_html(tmp_path / "cube.html", model, qpos, dt=0.05)
    assert path.stat().st_size > 0
    view = _view(path)
    assert view["opt"]["timestep"] == 0.05
    assert [len(g) for g in view["geoms"].values()] == [1, 1]  # the plane, the cube (not the ghost)
    xs = [x["pos"][0][0] for x in view["states"]["x"]]
    assert xs == pytest.approx(qpos[:, 0])


def test_side_by_side_pads_the_shorter_video_and_labels_draw():
    a = np.zeros((3, 10, 8, 3), np.uint8)
    b = np.full((1, 10, 6, 3), 7, np.uint8)
    both = render.side_by_side(a, b, gap=2)
    assert both.shape == (3, 10, 16, 3)
    assert (both[:, :, 10:] == 7).all() and (both[:, :, 8:10] == 255).all()
    labelled = render.label_frames(np.zeros((2, 40, 80, 3), np.uint8), ["a", "b"])
    assert labelled.any(axis=(1, 2, 3)).all()
    with pytest.raises(ValueError, match="one height"):
        render.side_by_side(a, np.zeros((1, 9, 6, 3), np.uint8))


def test_library_errors_name_the_argument(tiny, tmp_path):
    model, qpos = tiny
    frames = np.zeros((2, 8, 8, 3), np.uint8)
    with pytest.raises(ValueError, match="allowed suffixes"):
        render.write_video(tmp_path / "x.avi", frames)
    with pytest.raises(ValueError, match="uint8"):
        render.write_video(tmp_path / "x.gif", frames.astype(float))
    with pytest.raises(ValueError, match="allowed suffixes"):
        render.write_html(tmp_path / "x.gif", model, qpos, 0.1)
    with pytest.raises(ValueError, match=r"nq=7"):
        render.render_frames(model, qpos[:, :3])
    with pytest.raises(ValueError, match="width"):
        render.render_frames(model, qpos, width=4)
    with pytest.raises(ValueError, match="cameras"):
        render.check_camera(model, "overhead")
    if shutil.which("ffmpeg") is None:
        with pytest.raises(ValueError, match="ffmpeg"):
            render.write_video(tmp_path / "x.mp4", frames)


def test_gl_off_means_no_backend(monkeypatch):
    render.gl_available.cache_clear()
    monkeypatch.setenv("MUJOCO_GL", "off")
    try:
        assert render.gl_available() is None
    finally:
        render.gl_available.cache_clear()


@pytest.fixture(scope="module")
def box_attempts():
    """Three hand-made poses of the box scene: the hand lowered towards the box (no rollout)."""
    scene = grasp_scene.make_scene("box", seed=0)
    qpos = np.repeat(scene.mj_model.qpos0[None], 3, axis=0)
    qpos[:, scene.ids.hand_qpos[2]] = [0.35, 0.25, 0.16]
    outcome = {"reward": 0.5, "success": True, "rise": 0.08, "fingers_on_object": 3}
    made = [grasp_render.RecordedAttempt(reactive=r, qpos=qpos, dt=0.01, outcome=outcome) for r in (True, False)]
    return scene, made


def test_render_grasp_writes_a_gif_pair(box_attempts, gl, tmp_path):
    scene, made = box_attempts
    out = tmp_path / "pair.gif"
    summary = grasp_render.render_grasp(out, "box", 0, mode="pair", width=64, height=48, fps=50, attempts=(scene, made))
    assert summary["backend"] == gl and summary["paths"] == [str(out)] and out.stat().st_size > 0
    with Image.open(out) as gif:
        assert gif.size == (2 * 64 + 2, 48)
    assert [a["mode"] for a in summary["attempts"]] == ["reactive", "counterfactual"]


def test_render_grasp_falls_back_to_html_without_gl(box_attempts, monkeypatch, tmp_path):
    scene, made = box_attempts
    monkeypatch.setattr(render, "gl_available", lambda: None)
    summary = grasp_render.render_grasp(tmp_path / "one.gif", "box", 0, attempts=(scene, made[:1]))
    assert summary["backend"] == "html" and "no OpenGL" in summary["note"]
    path = tmp_path / "one.html"
    assert summary["paths"] == [str(path)] and path.stat().st_size > 0
    assert len(_view(path)["states"]["x"]) == 3


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--object", "cup"], "object='cup'"),
        (["--grasp", "7"], "index=7"),
        (["--out", "x.avi"], "allowed suffixes"),
        (["--camera", "90,-20"], "--camera"),
        (["--width", "4"], "width=4"),
    ],
)
def test_render_command_errors_are_one_line(capsys, argv, message):
    assert cli.main(["render", "grasp", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err and err.startswith("mpjax render: error:")


def test_render_command_needs_a_known_subject(capsys):
    assert cli.main(["render", "mesh"]) == 2
    assert "unknown task 'mesh'; valid: grasp, " in capsys.readouterr().err
