"""Pictures of grasp attempts: one attempt of the reactive controller (or its counterfactual, or
both side by side) in an MJX grasp scene, written as a GIF/MP4 or an interactive HTML view
(:mod:`mpjax.host.render`); ``mpjax render grasp`` is its command.

:func:`record_attempts` runs the attempts (a designed grasp, :func:`tasks.grasp_task.designed_grasp`,
in :func:`tasks.grasp_scene.make_scene`'s scene, with the default controller constants and
noise) in one compiled call with ``record="full"`` and returns each attempt's ``qpos`` per
control step (10 ms): the recorded state before every step the attempt ran, then its final
state. The attempts of one call share their key (placement and perception noise), so the
counterfactual (``reactive = 0``: the demonstrated preshape and no detractors) sees the same
object pose and edgels as the reactive attempt. Compiling the rollout takes most of the time
(``mpjax render grasp`` ran 2 minutes end to end on a 2-core CPU shared with another job).

:func:`render_grasp` turns them into pictures: every ``stride``-th control step,
``stride = round(1 / (fps · 10 ms))``, played in real time (1 / (stride · 10 ms) frames per
second: 14.3 for fps = 15), from :data:`GRASP_CAMERA` (a free camera on the object from the
+y side, where the fingers close in profile, looking over the clutter) unless another is given,
with a caption of the mode and time on each frame and, held for a second at the end, the
outcome (reward, rise, success). A ``.html`` path, or no GL backend (:func:`mpjax.host.render.gl_available`), writes
the HTML view instead (for a pair: one page per attempt, ``NAME-reactive.html`` and
``NAME-counterfactual.html``).
"""

from __future__ import annotations

import dataclasses
import math
import shutil
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from mpjax.host import render
from tasks import grasp_scene, grasp_task

MODES = ("reactive", "counterfactual", "pair")
GRASP_CAMERA = render.Camera(lookat=(0.0, 0.0, 0.14), distance=0.68, azimuth=270.0, elevation=-30.0)
HEADLIGHT = (0.35, 0.6)  # brighter than MuJoCo's default (0.1, 0.4): the scene has one light overhead
OUT_SUFFIXES = (*render.VIDEO_SUFFIXES, *render.HTML_SUFFIXES)
HOLD_S = 1.0  # the last frame, captioned with the outcome, is held this long in a video


@dataclasses.dataclass(frozen=True)
class RecordedAttempt:
    """One attempt: ``reactive`` (False: the counterfactual), ``qpos`` (T, nq) per control step
    (T = steps run + 1), ``dt`` (s, between rows) and its outcome (plain Python numbers)."""

    reactive: bool
    qpos: np.ndarray
    dt: float
    outcome: dict[str, Any]

    @property
    def mode(self) -> str:
        return "reactive" if self.reactive else "counterfactual"


def check_args(
    object: str,
    grasp: int,
    mode: str,
    out: str | Path | None,
    *,
    width: int = 320,
    height: int = 240,
    fps: float = 15.0,
) -> None:
    """``ValueError`` (one line naming the argument) for an unknown object, grasp index or mode, a
    bad output suffix (``.mp4`` without ``ffmpeg``), frame size or fps; cheap, so the command
    checks before it compiles."""
    grasp_task.designed_grasp(object, grasp)  # the object and the index
    if mode not in MODES:
        raise ValueError(f"mode={mode!r}: allowed are {', '.join(MODES)}")
    if out is not None and Path(out).suffix.lower() not in OUT_SUFFIXES:
        raise ValueError(f"out={str(out)!r}: allowed suffixes are {', '.join(OUT_SUFFIXES)}")
    if out is not None and Path(out).suffix.lower() == ".mp4" and shutil.which("ffmpeg") is None:
        raise ValueError(f"out={str(out)!r}: writing .mp4 needs ffmpeg on PATH (none found); use .gif or .html")
    if not isinstance(fps, int | float) or not math.isfinite(fps) or not 0.5 <= fps <= 100:
        raise ValueError(f"fps={fps!r}: allowed is a number in 0.5..100")
    for name, v in (("width", width), ("height", height)):
        if not isinstance(v, int) or not 16 <= v <= 1920:
            raise ValueError(f"{name}={v!r}: allowed is an integer in 16..1920")


def record_attempts(
    object: str,
    grasp: int = 0,
    *,
    seed: int = 0,
    n_clutter: int | None = None,
    mode: str = "reactive",
    key: int = 0,
) -> tuple[grasp_scene.GraspScene, list[RecordedAttempt]]:
    """Run a designed grasp's attempt(s) (module docstring) and return (scene, attempts): one
    attempt for ``mode`` ``"reactive"`` or ``"counterfactual"``, both (reactive first) for
    ``"pair"``. ``seed``, ``n_clutter``: the scene's clutter (:func:`tasks.grasp_scene.make_scene`);
    ``key``: the seed of the attempt's noise."""
    import jax
    import jax.numpy as jnp

    from mpjax.grasping import controller

    check_args(object, grasp, mode, None)
    scene = grasp_scene.make_scene(object, seed=seed, n_clutter=n_clutter)
    config = grasp_task.controller_config(scene)
    params = grasp_task.default_params(config)
    policy = controller.ReactiveGrasp(config)
    flags = {"reactive": [1.0], "counterfactual": [0.0], "pair": [1.0, 0.0]}[mode]
    b = len(flags)
    pos, rot = grasp_task.designed_grasp(object, grasp)
    task, task_axes, scene_edgels = grasp_task.scene_batch([scene], config, np.zeros(b, int))
    batch = grasp_task.attempts(scene_edgels, np.stack([pos] * b), np.stack([rot] * b), np.asarray(flags))
    keys = jnp.repeat(jax.random.PRNGKey(int(key))[None], b, axis=0)  # one noise draw for all
    out, traj = grasp_task.run(keys, task, policy, params, batch, record="full", task_axes=task_axes)
    out = jax.tree.map(np.asarray, out)
    states, final = np.asarray(traj.states.x), np.asarray(traj.final_state.x)
    length = np.asarray(traj.length)
    nq = int(scene.mj_model.nq)
    attempts = []
    for i, flag in enumerate(flags):
        qpos = np.concatenate([states[i, : length[i]], final[i][None]])[:, :nq]
        outcome = {
            "reward": float(out.reward[i]),
            "success": bool(out.success[i]),
            "rise": float(out.rise[i]),
            "fingers_on_object": int(out.fingers_on_object[i]),
            "clutter_contact": bool(out.clutter_contact[i]),
            "feasible": bool(out.feasible[i]),
            "finished": bool(out.finished[i]),
            "nonfinite": bool(np.asarray(traj.nonfinite)[i]),
        }
        attempts.append(RecordedAttempt(reactive=flag > 0.5, qpos=qpos, dt=float(task.dt), outcome=outcome))
    return scene, attempts


def _caption(a: RecordedAttempt) -> str:
    o = a.outcome
    verdict = "lifted" if o["success"] else "not lifted"
    return f"{a.mode}: reward {o['reward']:.2f}, rise {100 * o['rise']:.1f} cm, {verdict}"


def attempt_frames(
    scene: grasp_scene.GraspScene,
    attempt: RecordedAttempt,
    *,
    stride: int,
    width: int = 320,
    height: int = 240,
    camera: render.Camera | str | int | None = None,
    hold: int = 0,
    backend: str | None = None,
) -> np.ndarray:
    """(F, H, W, 3) captioned frames of every ``stride``-th pose (and the last), the last held
    ``hold`` more frames with the outcome's caption."""
    idx = np.arange(0, len(attempt.qpos), stride)
    if idx[-1] != len(attempt.qpos) - 1:
        idx = np.append(idx, len(attempt.qpos) - 1)
    cam = GRASP_CAMERA if camera is None else camera
    frames = render.render_frames(
        scene.mj_model, attempt.qpos[idx], width=width, height=height, camera=cam, headlight=HEADLIGHT, backend=backend
    )
    frames = render.label_frames(frames, [f"{attempt.mode}  t = {i * attempt.dt:.2f} s" for i in idx])
    if hold > 0:
        last = render.label_frames(frames[-1:], _caption(attempt))
        frames = np.concatenate([frames, np.repeat(last, hold, axis=0)])
    return frames


def render_grasp(
    out: str | Path,
    object: str = "box",
    grasp: int = 0,
    *,
    seed: int = 0,
    n_clutter: int | None = None,
    mode: str = "reactive",
    key: int = 0,
    width: int = 320,
    height: int = 240,
    fps: float = 15.0,
    camera: render.Camera | str | int | None = None,
    attempts: tuple[grasp_scene.GraspScene, list[RecordedAttempt]] | None = None,
) -> dict[str, Any]:
    """Record (:func:`record_attempts`, unless ``attempts`` gives its result) and write the
    attempt(s) to ``out`` (``.gif``, ``.mp4`` or ``.html``; module docstring).

    Returns:
      ``{"paths": [...], "backend": "egl" | "osmesa" | "glfw" | "html", "attempts": [{mode,
      outcome...}], "frames": F, "note": why the HTML view replaced a video, or ""}`` (F: frames
      of the video, or poses of the HTML view).

    Raises:
      ValueError: bad object, grasp, mode, suffix, size, fps or camera (before anything runs).
    """
    out = Path(out)
    check_args(object, grasp, mode, out, width=width, height=height, fps=fps)
    if camera is not None and not isinstance(camera, render.Camera):  # a named camera: is it there?
        render.check_camera(grasp_scene.make_scene(object, seed=seed, n_clutter=n_clutter).mj_model, camera)
    wants_html = out.suffix.lower() == ".html"
    backend = None if wants_html else render.gl_available()
    if attempts is None:
        attempts = record_attempts(object, grasp, seed=seed, n_clutter=n_clutter, mode=mode, key=key)
    scene, recorded = attempts
    summary: dict[str, Any] = {"attempts": [{"mode": a.mode, **a.outcome} for a in recorded], "note": ""}
    dt = recorded[0].dt
    if backend is not None:
        stride = max(1, round(1.0 / (fps * dt)))
        hold = round(HOLD_S / (stride * dt))
        try:
            videos = [
                attempt_frames(
                    scene, a, stride=stride, width=width, height=height, camera=camera, hold=hold, backend=backend
                )
                for a in recorded
            ]
        except (ImportError, OSError, RuntimeError, mujoco.FatalError) as err:  # the GL context failed after all
            summary["note"] = f"{backend} failed in this process ({type(err).__name__}: {err}); the HTML view instead"
        else:
            frames = render.side_by_side(*videos)
            render.write_video(out, frames, fps=1.0 / (stride * dt))
            summary.update(backend=backend, paths=[str(out)], frames=len(frames))
            return summary
    elif not wants_html:
        summary["note"] = "no OpenGL backend can render here: the HTML view instead"
    html = out.with_suffix(".html")  # the interactive view, one page per attempt
    paths = [html] if len(recorded) == 1 else [html.with_name(f"{html.stem}-{a.mode}.html") for a in recorded]
    for path, a in zip(paths, recorded, strict=True):
        render.write_html(path, scene.mj_model, a.qpos, dt)
    summary.update(backend="html", paths=[str(p) for p in paths], frames=max(len(a.qpos) for a in recorded))
    return summary


__all__ = [
    "GRASP_CAMERA",
    "MODES",
    "OUT_SUFFIXES",
    "RecordedAttempt",
    "attempt_frames",
    "check_args",
    "record_attempts",
    "render_grasp",
]
