"""Offscreen pictures of MuJoCo scenes: frames, videos and an interactive HTML view of a
sequence of poses (one ``qpos`` per frame), so that a person can *see* what a rollout did.

The input is a compiled ``mujoco.MjModel`` and a (T, nq) array of joint positions, e.g. the
``qpos`` part of an MJX task's recorded states (``trajectory.states.x[..., :model.nq]`` of a
``record="full"`` rollout). Each pose is put into a MuJoCo C ``MjData`` and completed by
``mj_forward``; nothing is simulated here, so the pictures show exactly the recorded poses.

* :func:`gl_available`: the OpenGL backend that can render offscreen in this process
  (``"egl"``, ``"osmesa"`` or ``"glfw"``), or ``None``. ``MUJOCO_GL``, where set, names the
  only backend tried; otherwise EGL, OSMesa and GLFW (GLFW only with a ``DISPLAY``) are tried
  in that order, each in a short subprocess (a failing GL driver may crash or hang a process).
  The answer is cached for the process.
* :func:`render_frames`: (T, H, W, 3) ``uint8`` RGB frames from a :class:`Camera` (a free
  camera: look-at point, distance, azimuth, elevation) or a camera of the model (name or id).
  It opens its own GL context of the chosen backend (``mujoco.egl.GLContext`` etc.) rather than
  ``mujoco.Renderer``'s, whose backend is fixed by ``MUJOCO_GL`` when ``mujoco`` is first
  imported. Frames larger than the model's ``<visual><global offwidth offheight>`` are
  rendered on a copy of the model with a larger offscreen buffer.
* :func:`fit_camera`: a free camera that keeps a sequence of poses in view (a planar chain face on).
* :func:`label_frames`, :func:`side_by_side`: a caption on each frame; videos next to each
  other (the shorter ones hold their last frame).
* :func:`write_video`: ``.gif`` (Pillow, always available) or ``.mp4`` (piped to an ``ffmpeg``
  found on ``PATH``; ``ValueError`` without one).
* :func:`write_html`: an interactive 3-D view (brax's HTML viewer, ``brax.io.html``: orbit with
  the mouse, play, pause, scrub). No GL is needed to write it. The page is self-contained
  (``offline=True``, the default; about 1 MB): three.js r150.1, its OrbitControls, lil-gui and
  pako (vendored in ``viewer_js/`` with their licences by ``scripts/vendor_viewer_js.sh``, the
  versions brax's page loads) and brax's viewer modules (from the installed brax) are inlined
  as ``data:`` URLs, so it opens without network access; ``offline=False`` writes brax's own
  small page, which loads them from public CDNs. Geoms
  with alpha 0 (collision-only shapes) are left out of it, as MuJoCo's renderer leaves them out
  of the frames; brax's viewer ignores the other alphas and MuJoCo's geom groups.

Example::

    frames = render_frames(model, qpos, width=320, height=240,
                           camera=Camera(lookat=(0, 0, 0.1), distance=0.8, azimuth=120, elevation=-25))
    write_video("out.gif", frames, fps=1 / (stride * dt))
    write_html("out.html", model, qpos, dt=stride * dt)

The grasp task's use of it (one attempt, or an attempt and its counterfactual side by side) is
``tasks.grasp_render`` and ``mpjax render grasp``; any registered task's rollout,
``tasks.task_render`` and ``mpjax render TASK``.
"""

from __future__ import annotations

import base64
import copy
import dataclasses
import functools
import importlib
import json
import os
import re
import shutil
import subprocess
import sys
import warnings
import zlib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

BACKENDS = ("egl", "osmesa", "glfw")
VIDEO_SUFFIXES = (".gif", ".mp4")
HTML_SUFFIXES = (".html",)
_OFF = ("disable", "disabled", "off", "false", "0")
BRAX_FOVY = 40.0  # the vertical field of view (degrees) of brax's HTML viewer

# the subprocess that tries one backend: a 16×16 picture of a red box must come back
_PROBE = """
import importlib, sys
import numpy as np
import mujoco
ctx = importlib.import_module("mujoco." + sys.argv[1]).GLContext(16, 16)
ctx.make_current()
m = mujoco.MjModel.from_xml_string(
    '<mujoco><worldbody><light pos="0 0 2"/><geom type="box" size=".1 .1 .1" rgba="1 0 0 1"/></worldbody></mujoco>'
)
d = mujoco.MjData(m)
mujoco.mj_forward(m, d)
con = mujoco.MjrContext(m, mujoco.mjtFontScale.mjFONTSCALE_100)
mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, con)
scn, cam = mujoco.MjvScene(m, 100), mujoco.MjvCamera()
mujoco.mjv_defaultFreeCamera(m, cam)
mujoco.mjv_updateScene(m, d, mujoco.MjvOption(), None, cam, mujoco.mjtCatBit.mjCAT_ALL, scn)
rect = mujoco.MjrRect(0, 0, 16, 16)
mujoco.mjr_render(rect, scn, con)
buf = np.zeros((16, 16, 3), np.uint8)
mujoco.mjr_readPixels(buf, None, rect, con)
print("ok" if buf[..., 0].max() > 0 else "black")
"""


@dataclasses.dataclass(frozen=True)
class Camera:
    """A free camera (MuJoCo's ``mjCAMERA_FREE``): it looks at ``lookat`` (world, m) from
    ``distance`` (m); ``azimuth`` (degrees) turns it about world z (0: looking along +x, 90:
    along +y), ``elevation`` (degrees, negative: from above) tilts it."""

    lookat: tuple[float, float, float] = (0.0, 0.0, 0.0)
    distance: float = 1.0
    azimuth: float = 90.0
    elevation: float = -30.0


def _candidates() -> tuple[str, ...]:
    env = os.environ.get("MUJOCO_GL", "").lower().strip()
    if env in _OFF:
        return ()
    if env in BACKENDS:
        return (env,)
    platform = os.environ.get("PYOPENGL_PLATFORM", "").lower().strip()
    if platform in ("egl", "osmesa"):  # this process has chosen PyOpenGL's platform already
        return (platform,)
    return tuple(b for b in BACKENDS if b != "glfw" or os.environ.get("DISPLAY"))


def _probe(backend: str, timeout: float = 60.0) -> bool:
    env = dict(os.environ, MUJOCO_GL=backend)
    env.pop("PYOPENGL_PLATFORM", None)
    if backend != "glfw":
        env["PYOPENGL_PLATFORM"] = backend
    try:
        proc = subprocess.run(
            [sys.executable, "-c", _PROBE, backend], env=env, capture_output=True, text=True, timeout=timeout
        )
    except (OSError, subprocess.TimeoutExpired):
        return False
    return proc.returncode == 0 and proc.stdout.strip().endswith("ok")


@functools.cache
def gl_available() -> str | None:
    """The OpenGL backend (``"egl"``, ``"osmesa"`` or ``"glfw"``) with which this process can
    render offscreen, or ``None`` (module docstring: which are tried, and how). Cached."""
    for backend in _candidates():
        if _probe(backend):
            return backend
    return None


def _gl_context(backend: str, width: int, height: int) -> Any:
    if backend not in BACKENDS:
        raise ValueError(f"backend={backend!r}: allowed are {', '.join(BACKENDS)}")
    return importlib.import_module(f"mujoco.{backend}").GLContext(width, height)


def _check_qpos(model: Any, qpos: Any) -> np.ndarray:
    q = np.asarray(qpos, np.float64)
    if q.ndim != 2 or q.shape[0] < 1 or q.shape[1] != model.nq:
        raise ValueError(f"qpos has shape {q.shape}: allowed is (T ≥ 1, nq={model.nq})")
    if not np.all(np.isfinite(q)):
        raise ValueError("qpos holds non-finite values: allowed are finite poses")
    return q


def _check_size(width: int, height: int) -> None:
    for name, v in (("width", width), ("height", height)):
        if not isinstance(v, int | np.integer) or not 8 <= int(v) <= 4096:
            raise ValueError(f"{name}={v!r}: allowed is an integer in 8..4096")


def _set_camera(model: Any, cam: Any, camera: Camera | str | int | None) -> None:
    import mujoco

    if camera is None:
        mujoco.mjv_defaultFreeCamera(model, cam)
        return
    if isinstance(camera, Camera):
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.lookat[:] = camera.lookat
        cam.distance, cam.azimuth, cam.elevation = camera.distance, camera.azimuth, camera.elevation
        return
    cid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera) if isinstance(camera, str) else int(camera)
    if not 0 <= cid < model.ncam:
        names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(model.ncam)]
        raise ValueError(f"camera={camera!r}: allowed is a Camera or one of the model's cameras {names}")
    cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
    cam.fixedcamid = cid


def check_camera(model: Any, camera: Camera | str | int | None) -> None:
    """``ValueError`` unless ``camera`` is ``None``, a :class:`Camera` or a camera of the model."""
    import mujoco

    _set_camera(model, mujoco.MjvCamera(), camera)


def fit_camera(
    model: Any,
    qpos: Any,
    *,
    azimuth: float = 90.0,
    elevation: float = 0.0,
    aspect: float = 4 / 3,
    margin: float = 1.15,
    fovy: float | None = None,
) -> Camera:
    """A free camera from ``azimuth``/``elevation`` that keeps every body, site and geom (its
    bounding sphere; planes left out) of every pose ``qpos`` (T, nq) in view: it looks at the
    centre of their bounding box from the distance at which the box, ``margin`` times larger,
    fills the vertical field of view ``fovy`` (degrees; default the model's ``<visual><global
    fovy>``) or the horizontal one of a frame ``aspect`` = width / height. The defaults (looking
    along +y, level) show a planar chain of the x-z plane face on."""
    import mujoco

    q = _check_qpos(model, qpos)
    data = mujoco.MjData(model)
    bounded = np.asarray(model.geom_rbound) > 0  # a plane's rbound is 0: unbounded
    radius = np.asarray(model.geom_rbound)[bounded, None]
    lows, highs = [np.zeros(3)], [np.zeros(3)]
    for pose in q:
        data.qpos[:] = pose
        mujoco.mj_kinematics(model, data)
        geoms = np.asarray(data.geom_xpos)[bounded]
        for p in (np.asarray(data.xpos[1:]), np.asarray(data.site_xpos), geoms - radius, geoms + radius):
            if p.size:
                lows.append(p.min(axis=0))
                highs.append(p.max(axis=0))
    low, high = np.min(lows, axis=0), np.max(highs, axis=0)
    center = 0.5 * (low + high)
    a, e = np.deg2rad(azimuth), np.deg2rad(elevation)
    forward = np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right = right / (np.linalg.norm(right) + 1e-12)
    up = np.cross(right, forward)
    corners = np.array([[x, y, z] for x in (low[0], high[0]) for y in (low[1], high[1]) for z in (low[2], high[2])])
    rel = corners - center
    half_w = float(np.abs(rel @ right).max()) * margin
    half_h = float(np.abs(rel @ up).max()) * margin
    depth = float(np.abs(rel @ forward).max())
    tan = np.tan(np.deg2rad(float(model.vis.global_.fovy if fovy is None else fovy)) / 2)
    distance = max(half_h / tan, half_w / (tan * aspect), 0.1) + depth
    lookat = (float(center[0]), float(center[1]), float(center[2]))
    return Camera(lookat=lookat, distance=distance, azimuth=azimuth, elevation=elevation)


def render_frames(
    model: Any,
    qpos: Any,
    *,
    width: int = 320,
    height: int = 240,
    camera: Camera | str | int | None = None,
    headlight: tuple[float, float] | None = None,
    sites: bool = False,
    backend: str | None = None,
) -> np.ndarray:
    """(T, height, width, 3) ``uint8`` RGB frames of the poses ``qpos`` (T, nq).

    Args:
      model: a ``mujoco.MjModel`` (not changed).
      qpos: one pose per frame; each is completed by ``mj_forward`` (velocities zero).
      camera: a :class:`Camera`, a camera of the model (name or id), or ``None``: MuJoCo's
        default free camera (the whole model in view).
      headlight: (ambient, diffuse) grey levels in [0, 1] of the light that moves with the
        camera, instead of the model's ``<visual><headlight>`` (MuJoCo's default: 0.1, 0.4).
      sites: draw the model's sites (MuJoCo's default look); off: only geoms.
      backend: the GL backend; ``None``: :func:`gl_available`.

    Raises:
      ValueError: bad shapes or sizes, an unknown camera.
      RuntimeError: no GL backend can render here (write :func:`write_html` instead).
    """
    import mujoco

    q = _check_qpos(model, qpos)
    _check_size(width, height)
    width, height = int(width), int(height)
    backend = gl_available() if backend is None else backend
    if backend is None:
        raise RuntimeError("no OpenGL backend can render offscreen here (see gl_available)")
    if headlight is not None and (len(headlight) != 2 or not all(0.0 <= float(v) <= 1.0 for v in headlight)):
        raise ValueError(f"headlight={headlight!r}: allowed is (ambient, diffuse) in [0, 1]")
    m = model
    small = m.vis.global_.offwidth < width or m.vis.global_.offheight < height
    if small or headlight is not None:
        m = copy.copy(model)  # the changes below go to a copy
        m.vis.global_.offwidth = max(width, m.vis.global_.offwidth)
        m.vis.global_.offheight = max(height, m.vis.global_.offheight)
        if headlight is not None:
            m.vis.headlight.ambient[:] = float(headlight[0])
            m.vis.headlight.diffuse[:] = float(headlight[1])
    data = mujoco.MjData(m)
    cam, opt = mujoco.MjvCamera(), mujoco.MjvOption()
    _set_camera(m, cam, camera)
    if not sites:
        opt.sitegroup[:] = 0
    ctx = _gl_context(backend, width, height)
    try:
        ctx.make_current()
        con = mujoco.MjrContext(m, mujoco.mjtFontScale.mjFONTSCALE_100)
        try:
            mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, con)
            scene = mujoco.MjvScene(m, maxgeom=max(1000, 4 * m.ngeom))
            rect = mujoco.MjrRect(0, 0, width, height)
            frames = np.empty((q.shape[0], height, width, 3), np.uint8)
            for t, pose in enumerate(q):
                data.qpos[:] = pose
                data.qvel[:] = 0.0
                mujoco.mj_forward(m, data)
                mujoco.mjv_updateScene(m, data, opt, None, cam, mujoco.mjtCatBit.mjCAT_ALL, scene)
                mujoco.mjr_render(rect, scene, con)
                mujoco.mjr_readPixels(frames[t], None, rect, con)
        finally:
            con.free()
    finally:
        ctx.free()
    return frames[:, ::-1]  # OpenGL's rows run bottom-up


def label_frames(frames: np.ndarray, texts: str | Sequence[str]) -> np.ndarray:
    """The frames with a caption in the top-left corner: one text for all or one per frame."""
    from PIL import Image, ImageDraw

    frames = np.asarray(frames, np.uint8)
    per = [texts] * len(frames) if isinstance(texts, str) else list(texts)
    if len(per) != len(frames):
        raise ValueError(f"{len(per)} texts for {len(frames)} frames: allowed is one text or one per frame")
    out = np.empty_like(frames)
    for t, (frame, text) in enumerate(zip(frames, per, strict=True)):
        img = Image.fromarray(frame)
        draw = ImageDraw.Draw(img)
        x0, y0, x1, y1 = draw.textbbox((4, 3), text)
        draw.rectangle((x0 - 2, y0 - 2, x1 + 2, y1 + 2), fill=(255, 255, 255))
        draw.text((4, 3), text, fill=(0, 0, 0))
        out[t] = np.asarray(img)
    return out


def side_by_side(*videos: np.ndarray, gap: int = 2) -> np.ndarray:
    """Videos (T_i, H, W_i, 3) next to each other, ``gap`` white columns between them; the
    shorter ones hold their last frame."""
    if not videos or any(np.ndim(v) != 4 for v in videos) or len({np.shape(v)[1] for v in videos}) != 1:
        raise ValueError("side_by_side: allowed are one or more (T, H, W, 3) videos of one height")
    n = max(len(v) for v in videos)
    padded = [np.concatenate([v, np.repeat(v[-1:], n - len(v), axis=0)]) for v in videos]
    white = np.full((n, videos[0].shape[1], gap, 3), 255, np.uint8)
    parts: list[np.ndarray] = []
    for k, v in enumerate(padded):
        parts += [white, v] if k else [v]
    return np.concatenate(parts, axis=2).astype(np.uint8)


def _check_suffix(path: Path, allowed: Sequence[str]) -> None:
    if path.suffix.lower() not in allowed:
        raise ValueError(f"path={str(path)!r}: allowed suffixes are {', '.join(allowed)}")


def write_video(path: str | os.PathLike, frames: np.ndarray, fps: float = 15.0) -> Path:
    """Write (T, H, W, 3) ``uint8`` frames as ``.gif`` (Pillow; looping; GIF keeps frame times in
    10 ms units) or ``.mp4`` (H.264 through ``ffmpeg`` on ``PATH``). Returns the path.

    Raises:
      ValueError: another suffix, bad frames or fps, ``.mp4`` without ``ffmpeg``.
    """
    path = Path(path)
    _check_suffix(path, VIDEO_SUFFIXES)
    frames = np.asarray(frames)
    if frames.ndim != 4 or frames.shape[0] < 1 or frames.shape[3] != 3 or frames.dtype != np.uint8:
        raise ValueError(f"frames {frames.shape} {frames.dtype}: allowed is (T ≥ 1, H, W, 3) uint8")
    if not np.isfinite(fps) or not 0.1 <= fps <= 100.0:
        raise ValueError(f"fps={fps!r}: allowed is a number in 0.1..100")
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() == ".gif":
        from PIL import Image

        images = [Image.fromarray(f) for f in frames]
        images[0].save(
            path, save_all=True, append_images=images[1:], duration=round(1000.0 / fps), loop=0, optimize=True
        )
        return path
    ffmpeg = shutil.which("ffmpeg")
    if ffmpeg is None:
        raise ValueError(f"path={str(path)!r}: writing .mp4 needs ffmpeg on PATH (none found); use .gif or .html")
    h, w = frames.shape[1:3]
    even = frames[:, : h - h % 2, : w - w % 2]  # yuv420p needs even sizes
    cmd = [ffmpeg, "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24"]
    cmd += ["-s", f"{even.shape[2]}x{even.shape[1]}", "-r", f"{fps:g}", "-i", "-"]
    cmd += ["-c:v", "libx264", "-pix_fmt", "yuv420p", str(path)]
    proc = subprocess.run(cmd, input=np.ascontiguousarray(even).tobytes(), capture_output=True)
    if proc.returncode != 0:
        raise RuntimeError(f"ffmpeg failed: {proc.stderr.decode(errors='replace').strip()}")
    return path


def html_view(model: Any, qpos: Any, dt: float, *, offline: bool = True, camera: Camera | None = None) -> str:
    """The HTML text of :func:`write_html` (a page whose view fills the browser window)."""
    import mujoco
    from brax.io import html as brax_html
    from brax.io import json as brax_json
    from brax.io import mjcf as brax_mjcf

    q = _check_qpos(model, qpos)
    if not np.isfinite(dt) or dt <= 0:
        raise ValueError(f"dt={dt!r}: allowed is a time step > 0 (s)")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # brax: "Brax System ... not actively being maintained"
        system = brax_mjcf.load_model(model)
    data = mujoco.MjData(model)
    states = []
    for pose in q:
        data.qpos[:] = pose
        data.qvel[:] = 0.0
        mujoco.mj_forward(model, data)
        x = _BraxFrame(pos=np.array(data.xpos[1:]), rot=np.array(data.xquat[1:]))  # bodies (not world), wxyz
        states.append(_BraxState(x=x))
    view = json.loads(brax_json.dumps(system, states))
    view["opt"]["timestep"] = float(dt)  # the viewer's clock: one frame per state
    for link, geoms in list(view["geoms"].items()):
        kept = [g for g in geoms if float(g["rgba"][3]) > 0.0]  # collision-only shapes are invisible
        view["geoms"][link] = kept
    if not offline:
        return brax_html.render_from_json(json.dumps(view), "100vh", False, None)
    return _offline_page(json.dumps(view), camera)


VIEWER_JS = Path(__file__).resolve().parent / "viewer_js"


def _data_url(text: str) -> str:
    return "data:text/javascript;base64," + base64.b64encode(text.encode()).decode("ascii")


@functools.cache
def _offline_scripts() -> tuple[str, str, str]:
    """(classic scripts, import map, the system decoder) of a page that needs no network: the
    vendored three.js/lil-gui/pako (``viewer_js/``, ``scripts/vendor_viewer_js.sh``) and brax's
    viewer modules from the installed brax, each inlined as a ``data:`` URL (base64: no text of
    theirs can end the page's ``<script>``). brax's modules import each other by relative path,
    which a ``data:`` URL cannot resolve: they are renamed to bare names of the import map."""
    import brax

    brax_js = Path(brax.__file__).resolve().parent / "visualizer" / "js"
    classic = "\n".join(
        f'<script src="{_data_url((VIEWER_JS / name).read_text())}"></script>'
        for name in ("three.min.js", "pako_inflate.min.js")
    )
    imports = {
        "three": _data_url((VIEWER_JS / "three-shim.js").read_text()),
        "three/addons/controls/OrbitControls.js": _data_url((VIEWER_JS / "OrbitControls.js").read_text()),
        "lilgui": _data_url((VIEWER_JS / "lil-gui.esm.min.js").read_text()),
    }
    for module in ("viewer", "animator", "selector", "system"):
        text = (brax_js / f"{module}.js").read_text()
        text = re.sub(r"from '\./(\w+)\.js'", r"from 'brax-\1'", text)
        imports[f"brax-{module}"] = _data_url(text)
    importmap = '<script type="importmap">' + json.dumps({"imports": imports}) + "</script>"
    return classic, importmap, _DECODE


# brax/visualizer/index.html's decoding of the system: base64 → zlib (pako) → JSON
_DECODE = """system = atob(system);
  system = system.split('').map(function(x){return x.charCodeAt(0);});
  system = pako.inflate(system);
  system = new TextDecoder("utf-8").decode(system);
  system = JSON.parse(system);"""


def _camera_js(camera: Camera | None) -> str:
    """Where the page's viewer starts: ``camera``'s eye and look-at point, held there (brax's
    viewer otherwise starts at (5, 8, 2) m and follows the first body: a 1 m chain is small)."""
    if camera is None:
        return ""
    a, e = np.deg2rad(camera.azimuth), np.deg2rad(camera.elevation)
    forward = np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
    eye = np.asarray(camera.lookat, float) - camera.distance * forward
    look = ", ".join(f"{v:.6g}" for v in camera.lookat)
    return f"""
  viewer.camera.follow = false;
  viewer.camera.followDistance = {camera.distance:.6g};
  viewer.camera.position.set({", ".join(f"{v:.6g}" for v in eye)});
  viewer.controls.target.set({look});
  viewer.controls.update();
  viewer.setDirty();"""


def _offline_page(system_json: str, camera: Camera | None = None) -> str:
    classic, importmap, decode = _offline_scripts()
    b64 = base64.b64encode(zlib.compress(system_json.encode())).decode("ascii")
    return f"""<!DOCTYPE html>
<html>
<head>
<meta charset="utf-8">
<title>mpjax rollout</title>
<style>body {{ margin: 0; padding: 0; }} #brax-viewer {{ height: 100vh; width: 100vw; overflow: hidden; }}</style>
{classic}
{importmap}
<script>
  var system = "{b64}";
  {decode}
</script>
</head>
<body>
<div id="brax-viewer"></div>
<script type="module">
  import {{Viewer}} from 'brax-viewer';
  const domElement = document.getElementById("brax-viewer");
  const viewer = new Viewer(domElement, system);
  window.viewer = viewer;{_camera_js(camera)}
</script>
</body>
</html>
"""


@dataclasses.dataclass
class _BraxFrame:  # what brax.io.json reads of a brax Transform: pos (L, 3), rot (L, 4)
    pos: np.ndarray
    rot: np.ndarray


@dataclasses.dataclass
class _BraxState:  # what brax.io.json reads of a brax State: x
    x: _BraxFrame


def write_html(
    path: str | os.PathLike, model: Any, qpos: Any, dt: float, *, offline: bool = True, camera: Camera | None = None
) -> Path:
    """Write an interactive 3-D view of the poses ``qpos`` (T, nq), one per ``dt`` seconds
    (brax's HTML viewer; module docstring). Needs no GL. ``camera``: where the self-contained
    page's view starts (e.g. :func:`fit_camera` with ``fovy=BRAX_FOVY``), else brax's default.
    Returns the path."""
    path = Path(path)
    _check_suffix(path, HTML_SUFFIXES)
    text = html_view(model, qpos, dt, offline=offline, camera=camera)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


__all__ = [
    "BACKENDS",
    "BRAX_FOVY",
    "HTML_SUFFIXES",
    "VIDEO_SUFFIXES",
    "Camera",
    "check_camera",
    "fit_camera",
    "gl_available",
    "html_view",
    "label_frames",
    "render_frames",
    "side_by_side",
    "write_html",
    "write_video",
]
