"""Pictures of task rollouts (tasks.task_render, ``mpjax render TASK``): a GIF of the pendulum in
its MJCF (frame count, moving frames), its HTML view screenshotted in headless Chromium (the
robot on the canvas), the stick-figure/torque PNG of a chain, the states/actions PNG of a point
mass, the kinematics of the stick figures against MuJoCo's, the fallback without OpenGL and the
one-line CLI errors. A run directory of ``mpjax train`` rendered: tests/test_train.py (it reuses
that module's compiled training programs).

One rollout program per task and batch shape: the pendulum's (1 episode, 20 steps) serves the
GIF, the HTML view and the fallback. The MJX twins take 20-60 s to compile on the 2-core CPU and
are not rolled out here; their pictures go through the same code with the same qpos layout
(their MJCF is checked by ``test_the_stick_figures_are_mujocos_kinematics``)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess

import mujoco
import numpy as np
import pytest
from PIL import Image

from mpjax import cli
from mpjax.host import render
from tasks import registry, task_render
from tests import test_render

gl = test_render.gl  # the fixture: the OpenGL backend, or skip
PEND = {"horizon": 20}  # 1 s of the pendulum at dt = 0.05


@pytest.fixture(scope="module")
def pendulum_gif(gl, tmp_path_factory):
    out = tmp_path_factory.mktemp("gif") / "pendulum.gif"
    summary = task_render.render_task(out, "pendulum-swingup", policy="random", overrides=PEND, fps=20.0, seed=3)
    return out, summary


def test_the_video_has_one_frame_per_step_and_moves(pendulum_gif, gl):
    out, summary = pendulum_gif
    assert summary["backend"] == gl and summary["paths"] == [str(out)] and summary["episodes"] == 1
    length = summary["length"][0]
    assert length == PEND["horizon"]  # the swing-up never terminates
    hold = round(task_render.HOLD_S / 0.05)  # fps 20 at dt 0.05: every step is a frame (stride 1)
    assert summary["frames"] == length + 1 + hold
    with Image.open(out) as gif:
        frames, durations = [], []
        for i in range(gif.n_frames):
            gif.seek(i)
            frames.append(np.asarray(gif.convert("RGB"), np.int16))
            durations.append(gif.info["duration"])
    # Pillow stores the held copies of the last frame as one frame of their summed duration
    assert len(frames) == length + 2
    assert durations[:-1] == [50] * (length + 1) and durations[-1] == 50 * hold
    assert frames[0].shape == (240, 320, 3)
    body = [f[40:] for f in frames]  # below the caption
    moved = [np.abs(b - body[0]).max(axis=-1) > 40 for b in body[1:]]
    assert all(m.sum() > 20 for m in moved[4:])  # the rod has left its first pose
    assert len({b.tobytes() for b in body}) > length // 2  # and keeps moving
    # the rod is blue-grey on the light sky, the pivot red
    blue = (body[0][..., 2] > body[0][..., 0] + 40).sum()
    red = ((body[0][..., 0] > 180) & (body[0][..., 1] < 110)).sum()
    assert blue > 300 and red > 20


@pytest.mark.skipif(shutil.which("ffprobe") is None, reason="no ffmpeg/ffprobe on PATH (make render installs them)")
def test_an_mp4_has_every_frame(pendulum_gif, tmp_path):
    _, gif_summary = pendulum_gif
    out = tmp_path / "pendulum.mp4"
    summary = task_render.render_task(out, "pendulum-swingup", policy="random", overrides=PEND, fps=20.0, seed=3)
    probe = ["ffprobe", "-v", "error", "-count_frames", "-select_streams", "v:0"]
    probe += ["-show_entries", "stream=nb_read_frames,width,height", "-of", "json", str(out)]
    stream = json.loads(subprocess.run(probe, capture_output=True, text=True, check=True).stdout)["streams"][0]
    assert int(stream["nb_read_frames"]) == summary["frames"] == gif_summary["frames"]
    assert (stream["width"], stream["height"]) == (320, 240)


@pytest.fixture(scope="module")
def chromium():
    """A headless Chromium; installed with apt-get where missing (root, Debian/Ubuntu)."""
    names = ("chromium", "chromium-browser", "google-chrome")
    exe = next((shutil.which(n) for n in names if shutil.which(n)), None)
    why = "no chromium on PATH"
    if exe is None and shutil.which("apt-get") and os.geteuid() == 0:
        env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
        install = ["apt-get", "install", "-y", "--no-install-recommends", "chromium"]
        try:
            proc = subprocess.run(install, capture_output=True, text=True, env=env, timeout=600)
            if proc.returncode != 0:  # a fresh machine may not have the package lists yet
                subprocess.run(["apt-get", "update"], capture_output=True, env=env, timeout=600)
                proc = subprocess.run(install, capture_output=True, text=True, env=env, timeout=600)
            why = f"apt-get install chromium failed: {proc.stderr.strip().splitlines()[-1:]}"
        except (OSError, subprocess.TimeoutExpired) as err:
            why = f"apt-get install chromium failed: {err}"
        exe = shutil.which("chromium")
    if exe is None:
        pytest.skip(f"cannot screenshot the HTML view: {why}")
    return exe


def _screenshot(exe: str, page, png, tmp_path) -> np.ndarray:
    cmd = [exe, "--headless", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"]
    cmd += [f"--user-data-dir={tmp_path / 'profile'}", "--window-size=480,360", "--virtual-time-budget=2000"]
    cmd += [f"--screenshot={png}", page.as_uri()]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert png.exists(), proc.stderr[-2000:]
    return np.asarray(Image.open(png).convert("RGB"), np.int16)


def test_the_html_view_shows_the_robot_in_chromium(pendulum_gif, chromium, tmp_path):
    page = tmp_path / "pendulum.html"
    summary = task_render.render_task(page, "pendulum-swingup", policy="random", overrides=PEND, seed=3)
    assert summary["backend"] == "html" and summary["frames"] == PEND["horizon"] + 1
    text = page.read_text()
    assert "https://" not in text.split("var system")[0]  # self-contained: nothing loads from the network
    shot = _screenshot(chromium, page, tmp_path / "shot.png", tmp_path)
    assert shot.shape == (360, 480, 3)
    canvas = shot[30:]  # below the viewer's "Controls" bar
    background = np.array([160, 160, 160])  # brax's scene.background 0xa0a0a0
    off = np.abs(canvas - background).max(axis=-1) > 25
    rod = (canvas[..., 2] > canvas[..., 0] + 25) & off  # the capsule's blue
    pivot = (canvas[..., 0] > canvas[..., 2] + 40) & off  # the red ball at the origin
    assert rod.sum() > 300 and pivot.sum() > 20, (rod.sum(), pivot.sum())
    rows = np.nonzero(rod.any(axis=1))[0]
    assert rows.max() - rows.min() > 60  # a rod, not a speck: the camera frames the motion


def _rgb(path) -> np.ndarray:
    with Image.open(path) as img:
        return np.asarray(img.convert("RGB"), np.int16)


def test_state_and_action_png_of_a_point_mass(tmp_path):
    out = tmp_path / "puddle.png"
    summary = task_render.render_task(out, "puddle-2d", policy="random", overrides={"horizon": 10}, episodes=2)
    assert summary["backend"] == "matplotlib" and len(summary["returns"]) == 2
    img = _rgb(out)
    assert img.shape == (560, 800, 3) and (np.ptp(img, axis=-1) > 80).sum() > 2000


@pytest.mark.parametrize("name", ["pendulum-swingup", "acrobot-swingup", "balance-2link", "balance-4link"])
def test_the_stick_figures_are_mujocos_kinematics(name):
    """chain_points (the PNG) equals MuJoCo's link ends in the task's MJCF (the video)."""
    task = registry.make(name)
    model = task_render.picture_model(name)
    assert task_render.picture_model(f"{name}-mjx").nq == model.nq
    nq = model.nq
    rng = np.random.default_rng(0)
    x = np.zeros((5, task.spec.state_dim))
    x[:, :nq] = rng.uniform(-1.5, 1.5, (5, nq))
    points = task_render.chain_points(task, x)
    assert points.shape == (5, nq + 1, 2)
    data = mujoco.MjData(model)
    for xi, pts in zip(x, points, strict=True):
        data.qpos[:] = xi[:nq]
        mujoco.mj_kinematics(model, data)
        ends = np.array(data.site_xpos)[:, [0, 2]]  # one "<link>_end" site per link: world (x, z)
        np.testing.assert_allclose(pts[1:], ends, atol=2e-5)
        np.testing.assert_allclose(pts[0], 0.0, atol=1e-7)
    assert task_render.chain_points(registry.make("puddle-2d"), np.zeros((2, 4))) is None


def test_no_gl_writes_the_html_view_instead(pendulum_gif, monkeypatch, tmp_path):
    monkeypatch.setattr(render, "gl_available", lambda: None)
    summary = task_render.render_task(tmp_path / "p.gif", "pendulum-swingup", policy="random", overrides=PEND, seed=3)
    assert summary["backend"] == "html" and "no OpenGL" in summary["note"]
    assert summary["paths"] == [str(tmp_path / "p.html")] and (tmp_path / "p.html").stat().st_size > 0


def test_stick_figure_png_of_a_chain(tmp_path):
    """The figure of a chain: the strip of postures (black links on white), angles and torques
    (a run directory of ``mpjax train`` rendered to PNG: tests/test_train.py)."""
    out = tmp_path / "pendulum.png"
    summary = task_render.render_task(out, "pendulum-swingup", policy="random", overrides=PEND, episodes=3)
    assert summary["backend"] == "matplotlib" and len(summary["returns"]) == 3
    img = _rgb(out)
    assert img.shape == (820, 900, 3)
    assert (img[90:300].max(axis=-1) < 60).sum() > 500
    assert (np.ptp(img[330:], axis=-1) > 80).sum() > 2000


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["mesh"], "unknown task 'mesh'; valid: grasp, pendulum-swingup"),
        (["puddle-2d", "--out", "x.gif"], "has no MJCF to render; allowed suffix is .png"),
        (["puddle-2d", "--out", "x.avi"], "allowed suffixes"),
        (["puddle-2d", "--object", "can"], "--object: only for `mpjax render grasp`"),
        (["puddle-2d", "--policy", "nowhere"], "not zero, random or a run directory"),
        (["puddle-2d", "--episodes", "0"], "--episodes"),
        (["grasp", "--policy", "random"], "not for `mpjax render grasp`"),
    ],
)
def test_render_task_errors_are_one_line(capsys, argv, message):
    assert cli.main(["render", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err and err.startswith("mpjax render: error:")
