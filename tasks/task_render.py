"""Pictures of a registered task's rollout (``mpjax render TASK``): a video or an interactive
HTML view where the task has an MJCF, stick-figure and torque plots for every task.

:func:`render_task` rolls ``episodes`` episodes of a policy out through the one rollout loop
(:func:`mpjax.rollout.rollout_batch`, ``record="full"``, one compiled call) and writes ``out``:

* ``.gif`` / ``.mp4`` -- episode 0 through MuJoCo's offscreen renderer
  (:func:`mpjax.host.render.render_frames`) with a camera fitted to the motion (the chains move
  in the x-z plane: seen along +y), every ``stride``-th control step,
  ``stride = max(1, round(1 / (fps · dt)))``, played in real time (``1 / (stride · dt)`` frames
  per second), captioned with the time, the last frame held :data:`HOLD_S` with the return.
  Without an OpenGL backend (:func:`mpjax.host.render.gl_available`) or where the context fails,
  the HTML view is written instead (``out`` with ``.html``) and the summary's ``note`` says why.
* ``.html`` -- episode 0 as brax's interactive viewer (:func:`mpjax.host.render.write_html`,
  self-contained: it opens without network access).
* ``.png`` -- :func:`mpjax.host.motion_plot.plot_motion`: for a planar chain (the pendulum, the
  acrobot, the double pendulum, the balancers, the 3-link arm, and their MJX twins, whose state
  has the analytic layout x = [q, q̇]) a strip of episode 0's postures with the joint angles
  and torques of all episodes (thesis Figs. 7.4, 8.8, 10.6); for the other tasks (point masses,
  the cannon, the bandit) their states and actions over time.

Which tasks have an MJCF: the ``*-mjx`` twins (:mod:`tasks.mjx_tasks`) and the analytic tasks
they mirror (:data:`tasks.mjcf.GENERATORS`): an analytic rollout of those is shown in its
twin's MJCF (generated from the task's own, possibly overridden, parameters), which uses the
same joint layout. The other tasks have none: a video or HTML path is refused (``.png`` only).

**Policies** (``policy``): ``"zero"`` / ``"random"`` (:data:`mpjax.policies.BUILTIN`), or a
:class:`RunSource`: what rolls out a trained θ and names its task. A run directory of ``mpjax
train`` is one (:func:`tasks.experiments.train_runs.load_run`, one layer up: it rolls θ out
through the run's own training problem); ``mpjax render TASK --policy RUN_DIR`` reads it there.
"""

from __future__ import annotations

import dataclasses
import math
import shutil
from pathlib import Path
from typing import Any, Protocol

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from mpjax import policies
from mpjax.host import motion_plot, render
from mpjax.types import Task
from tasks import mjcf, registry

PNG_SUFFIXES = (".png",)
OUT_SUFFIXES = (*render.VIDEO_SUFFIXES, *render.HTML_SUFFIXES, *PNG_SUFFIXES)
HEADLIGHT = (0.45, 0.7)  # the generated MJCFs have no light: MuJoCo's default headlight is dim
HOLD_S = 1.0  # the last frame, captioned with the return, is held this long in a video


# ---------------------------------------------------------------------------------------
# A policy that is not built in


class RunSource(Protocol):
    """A trained policy to show: its task (a registry name), its task overrides, a label, what
    the summary reports of it (``info``), and ``record(overrides, episodes, seed) -> (task,
    Recording)``: the task built with ``{**overrides-of-the-run, **overrides}`` and
    ``episodes`` episodes (keys from ``seed``) of the policy on it."""

    @property
    def task(self) -> str: ...

    @property
    def overrides(self) -> dict: ...

    @property
    def label(self) -> str: ...

    @property
    def info(self) -> dict: ...

    def record(self, overrides: dict, episodes: int, seed: int) -> tuple[Task, Recording]: ...


# ---------------------------------------------------------------------------------------
# Geometry


def _analytic(task: Task) -> Task:
    return getattr(task, "base", None) or task  # an MJX mirror shows its analytic task's layout


def chain_points(task: Task, x: np.ndarray) -> np.ndarray | None:
    """(..., J, 2) the pivot, the joints and the chain's end (world x, up; m) of states x (..., S)
    of a planar chain task (or its MJX twin); None for a task that is no chain."""
    from mpjax.dynamics import nlink
    from tasks import acrobot, arm3, balance, double_pendulum, pendulum

    base = _analytic(task)
    x = np.asarray(x, float)
    lead = x.shape[:-1]
    flat = x.reshape(-1, x.shape[-1])
    if isinstance(base, pendulum.PendulumSwingup):  # θ from the top: tip l (−sin θ, cos θ)
        l = float(base.params.model.length)
        th = flat[:, 0]
        pts = np.stack([np.zeros((len(th), 2)), l * np.stack([-np.sin(th), np.cos(th)], -1)], 1)
    elif isinstance(base, acrobot.AcrobotSwingup):  # θ₁ from hanging down (Sutton & Barto)
        p = base.params.model
        a1, a12 = flat[:, 0], flat[:, 0] + flat[:, 1]
        p1 = float(p.l1) * np.stack([np.sin(a1), -np.cos(a1)], -1)
        p2 = p1 + float(p.l2) * np.stack([np.sin(a12), -np.cos(a12)], -1)
        pts = np.stack([np.zeros_like(p1), p1, p2], 1)
    elif isinstance(base, double_pendulum.DoublePendulumSwingup | balance.Balance):
        chain = base.params.model if isinstance(base, double_pendulum.DoublePendulumSwingup) else base.params.chain
        n = chain.n_links
        fk = jax.jit(jax.vmap(lambda q: nlink.joint_positions(chain, q)))
        pts = np.asarray(fk(jnp.asarray(flat[:, :n], chain.mass.dtype)))
    elif isinstance(base, arm3.Arm3Reach):
        fk = jax.jit(jax.vmap(lambda q: arm3.joint_points(base.params, q)))
        pts = np.asarray(fk(jnp.asarray(flat[:, :3], base.dtype)))
    else:
        return None
    return pts.reshape(*lead, *pts.shape[1:])


def n_angles(task: Task) -> int:
    """How many leading state entries are joint angles (q of x = [q, q̇]; arm3: all three)."""
    from tasks import arm3

    base = _analytic(task)
    return 3 if isinstance(base, arm3.Arm3Reach) else base.spec.state_dim // 2


def mjcf_text(name: str, overrides: dict | None = None) -> str | None:
    """The MJCF of task ``name`` built with ``overrides`` (its own, or its MJX twin's), or None
    where it has none (module docstring)."""
    from tasks import mjx_tasks

    entry = registry.entry(name)
    if isinstance(entry, mjx_tasks.MjxEntry):
        return entry.mjcf(**(overrides or {}))
    if name in mjcf.GENERATORS:
        return mjcf.GENERATORS[name](entry.build(**(overrides or {})))
    return None


def picture_model(name: str, overrides: dict | None = None) -> Any:
    """The ``mujoco.MjModel`` that the pictures of task ``name`` show, or None where it has no
    MJCF: the task's MJCF (same bodies, joints and qpos layout) with a backdrop that the physics
    does not need — a light gradient sky, a light above the front, and a red ball at the world
    origin (the pivot of every chain) so that the motion has a fixed reference."""
    text = mjcf_text(name, overrides)
    if text is None:
        return None
    spec = mujoco.MjSpec.from_string(text)
    spec.add_texture(
        name="mpjax_sky",
        type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
        rgb1=[1.0, 1.0, 1.0],
        rgb2=[0.72, 0.78, 0.85],
        width=64,
        height=64,
    )
    spec.worldbody.add_light(name="mpjax_light", pos=[0.0, -4.0, 4.0], dir=[0.0, 1.0, -1.0])
    spec.worldbody.add_geom(
        name="mpjax_pivot",
        type=mujoco.mjtGeom.mjGEOM_SPHERE,
        size=[0.05, 0.0, 0.0],
        rgba=[0.85, 0.25, 0.2, 1.0],
        contype=0,
        conaffinity=0,
    )
    return spec.compile()


def has_mjcf(name: str) -> bool:
    from tasks import mjx_tasks

    return isinstance(registry.entry(name), mjx_tasks.MjxEntry) or name in mjcf.GENERATORS


# ---------------------------------------------------------------------------------------
# Rollout and pictures


def check_args(
    name: str,
    out: str | Path,
    *,
    episodes: int | None = None,
    width: int = 320,
    height: int = 240,
    fps: float = 20.0,
) -> None:
    """``ValueError`` (one line naming the argument) for an unknown task, a bad suffix (a video
    or HTML path for a task without an MJCF, ``.mp4`` without ``ffmpeg``), frame size, fps or
    episode count; cheap, so the command checks before it compiles."""
    registry.entry(name)
    suffix = Path(out).suffix.lower()
    if suffix not in OUT_SUFFIXES:
        raise ValueError(f"out={str(out)!r}: allowed suffixes are {', '.join(OUT_SUFFIXES)}")
    if suffix != ".png" and not has_mjcf(name):
        raise ValueError(f"out={str(out)!r}: task {name!r} has no MJCF to render; allowed suffix is .png")
    if suffix == ".mp4" and shutil.which("ffmpeg") is None:
        raise ValueError(f"out={str(out)!r}: writing .mp4 needs ffmpeg on PATH (none found); use .gif or .html")
    if not isinstance(fps, int | float) or not math.isfinite(fps) or not 0.5 <= fps <= 100:
        raise ValueError(f"fps={fps!r}: allowed is a number in 0.5..100")
    for label, v in (("width", width), ("height", height)):
        if not isinstance(v, int) or not 16 <= v <= 1920:
            raise ValueError(f"{label}={v!r}: allowed is an integer in 16..1920")
    if episodes is not None and (not isinstance(episodes, int) or not 1 <= episodes <= 10_000):
        raise ValueError(f"episodes={episodes!r}: allowed is an integer in 1..10000")


@dataclasses.dataclass(frozen=True)
class Recording:
    """Rolled-out episodes as NumPy: ``x`` (E, T + 1, S) the states before each step and, at
    row ``length``, the final one (rows after it repeat it); ``actions`` (E, T, A); ``valid``
    (E, T); ``length``, ``returns`` (E,); ``dt`` (s)."""

    x: np.ndarray
    actions: np.ndarray
    valid: np.ndarray
    length: np.ndarray
    returns: np.ndarray
    dt: float

    def poses(self, episode: int = 0) -> np.ndarray:
        """(length + 1, S) episode ``episode``'s states up to and with its final state."""
        return self.x[episode, : int(self.length[episode]) + 1]


def record(task: Task, policy: Any, params: Any, *, episodes: int = 1, seed: int = 0) -> Recording:
    """Roll out ``episodes`` episodes (keys from ``seed``) in one call and keep what the pictures need."""
    from mpjax import rollout as ro

    keys = ro.episode_keys(jax.random.PRNGKey(seed), episodes)
    traj = jax.block_until_ready(ro.rollout_batch(keys, task, policy, params, record="full", mesh=None))
    return recording(traj, float(task.spec.dt))


def recording(traj: Any, dt: float) -> Recording:
    """The :class:`Recording` of a batched ``record="full"`` trajectory (E, …) at step ``dt``."""
    states, final = np.asarray(traj.states.x), np.asarray(traj.final_state.x)
    length = np.asarray(traj.length)
    horizon = states.shape[1]
    x = np.concatenate([states, final[:, None]], axis=1)
    after = np.arange(horizon + 1)[None, :] > length[:, None]
    x = np.where(after[..., None], final[:, None], x)
    x[np.arange(len(length)), length] = final
    valid = np.arange(horizon)[None, :] < length[:, None]
    return Recording(
        x=x,
        actions=np.asarray(traj.actions),
        valid=valid,
        length=length,
        returns=np.asarray(traj.episode_return),
        dt=dt,
    )


def render_task(
    out: str | Path,
    name: str | None,
    *,
    policy: str | RunSource = "zero",
    overrides: dict | None = None,
    episodes: int | None = None,
    seed: int = 0,
    width: int = 320,
    height: int = 240,
    fps: float = 20.0,
    camera: render.Camera | str | int | None = None,
) -> dict[str, Any]:
    """Roll out and write ``out`` (module docstring). ``name``: the task (None: a RunSource's);
    ``overrides``: task overrides on top of the run's; ``episodes``: default 1 for a video or
    HTML view (episode 0 is shown), 10 for a PNG.

    Returns:
      ``{"task", "policy", "paths", "backend": "egl" | "osmesa" | "glfw" | "html" | "matplotlib",
      "frames": F (video frames, HTML poses or plotted steps of episode 0), "episodes",
      "returns": [...], "length": [...], "note", "run": a RunSource's ``info``}``.
    """
    out = Path(out)
    if isinstance(policy, str):
        if policy not in policies.BUILTIN:
            raise ValueError(
                f"policy={policy!r}: allowed are {', '.join(policies.BUILTIN)} or a RunSource "
                "(a run directory: tasks.experiments.train_runs.load_run)"
            )
        if name is None:
            raise ValueError(f"policy={policy!r} needs a task")
        task_name, run_overrides = name, {}
    else:
        if name is not None and name != policy.task:
            raise ValueError(f"policy={policy.label!r} is a run of task {policy.task!r}, not {name!r}")
        task_name, run_overrides = policy.task, dict(policy.overrides)
    check_args(task_name, out, episodes=episodes, width=width, height=height, fps=fps)
    merged = {**run_overrides, **(overrides or {})}
    suffix = out.suffix.lower()
    n_episodes = episodes if episodes is not None else (10 if suffix == ".png" else 1)
    model = picture_model(task_name, merged) if suffix != ".png" else None
    if model is not None and camera is not None and not isinstance(camera, render.Camera):
        render.check_camera(model, camera)  # a named camera: is it there? (before the rollout)
    if isinstance(policy, str):
        task = registry.make(task_name, **merged)
        rec = record(task, *policies.builtin(policy, task), episodes=n_episodes, seed=seed)
        label = policy
    else:
        task, rec = policy.record(overrides or {}, n_episodes, seed)
        label = policy.label
    summary: dict[str, Any] = {
        "task": task_name,
        "policy": label,
        "episodes": n_episodes,
        "returns": [float(r) for r in rec.returns],
        "length": [int(v) for v in rec.length],
        "note": "",
    }
    if not isinstance(policy, str):
        summary["run"] = dict(policy.info)
    if suffix == ".png":
        return {**summary, **_write_png(out, task, task_name, label, rec)}
    qpos = rec.poses(0)[:, : model.nq]
    if suffix in render.VIDEO_SUFFIXES:
        backend = render.gl_available()
        if backend is None:
            summary["note"] = "no OpenGL backend can render here: the HTML view instead"
        else:
            try:
                frames = _video_frames(model, qpos, rec, width, height, fps, camera, backend)
            except (ImportError, OSError, RuntimeError, mujoco.FatalError) as err:  # the GL context failed after all
                summary["note"] = (
                    f"{backend} failed in this process ({type(err).__name__}: {err}); the HTML view instead"
                )
            else:
                stride = max(1, round(1.0 / (fps * rec.dt)))
                render.write_video(out, frames, fps=1.0 / (stride * rec.dt))
                return {**summary, "backend": backend, "paths": [str(out)], "frames": len(frames)}
    html = out.with_suffix(".html")
    if isinstance(camera, render.Camera):
        cam = camera
    else:  # brax's camera, in a wide browser window
        cam = render.fit_camera(model, qpos, aspect=16 / 9, fovy=render.BRAX_FOVY)
    render.write_html(html, model, qpos, rec.dt, camera=cam)
    return {**summary, "backend": "html", "paths": [str(html)], "frames": len(qpos)}


def _video_frames(model, qpos, rec: Recording, width, height, fps, camera, backend) -> np.ndarray:
    stride = max(1, round(1.0 / (fps * rec.dt)))
    idx = np.arange(0, len(qpos), stride)
    if idx[-1] != len(qpos) - 1:
        idx = np.append(idx, len(qpos) - 1)
    cam = render.fit_camera(model, qpos, aspect=width / height) if camera is None else camera
    frames = render.render_frames(
        model, qpos[idx], width=width, height=height, camera=cam, headlight=HEADLIGHT, backend=backend
    )
    frames = render.label_frames(frames, [f"t = {i * rec.dt:.2f} s" for i in idx])
    hold = round(HOLD_S / (stride * rec.dt))
    if hold > 0:
        last = render.label_frames(frames[-1:], f"t = {idx[-1] * rec.dt:.2f} s, return {rec.returns[0]:.4g}")
        frames = np.concatenate([frames, np.repeat(last, hold, axis=0)])
    return frames


def _write_png(out: Path, task: Task, name: str, label: str, rec: Recording) -> dict[str, Any]:
    horizon = rec.actions.shape[1]
    states = rec.x[:, :horizon]
    points = chain_points(task, states)
    times = np.arange(horizon) * rec.dt
    finite = rec.returns[np.isfinite(rec.returns)]
    mean = f"mean return {finite.mean():.4g}" if finite.size else "no finite return"
    title = f"{name}, policy {label}: {mean}"
    if points is None:  # a point mass, a bandit: its states and actions
        names: dict[str, Any] = {"state_names": [f"x[{i}]" for i in range(states.shape[-1])], "prefix": "a[{}]"}
    else:  # a chain: its postures, joint angles and torques
        k = n_angles(task)
        names = {"points": points, "n_angles": k, "state_names": [f"q{i + 1}" for i in range(k)], "prefix": "u{}"}
    prefix = names.pop("prefix")
    action_names = [prefix.format(i + (points is not None)) for i in range(rec.actions.shape[-1])]
    motion_plot.plot_motion(out, times, states, rec.actions, rec.valid, title=title, action_names=action_names, **names)
    return {"backend": "matplotlib", "paths": [str(out)], "frames": int(rec.length[0])}


__all__ = [
    "OUT_SUFFIXES",
    "Recording",
    "RunSource",
    "chain_points",
    "check_args",
    "has_mjcf",
    "mjcf_text",
    "picture_model",
    "record",
    "recording",
    "render_task",
]
