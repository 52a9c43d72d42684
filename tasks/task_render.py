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

**Policies** (``policy``): ``"zero"`` / ``"random"`` (:data:`mpjax.policies.BUILTIN`), or a run
directory of ``mpjax train`` (:mod:`tasks.experiments.train`). What is read of it (:func:`load_run`):

* ``config.json``: the run's :class:`~tasks.experiments.train.TrainConfig` (the whole resolved
  config, or the identity part the run loop writes first), resolved again by
  :func:`tasks.experiments.train.resolve`: its ``task``, ``task_set`` overrides,
  ``representation`` (linear, dmp, pmp, templates) and the representation's settings;
* ``checkpoints/`` (orbax, :class:`mpjax.host.runloop.Checkpointer`): the latest checkpoint's
  state is read without a template; θ is its leaf ``best_x`` (the trials' stacked
  :class:`mpjax.search.base.SearchCarry` best samples), else the leaf ``mean`` (a search
  State's mean), found at any depth (the first in key order). A leading trials axis (R, n) is
  allowed: the trial with the lowest finite ``best_f`` is taken unless ``trial`` names one.

θ is the searched vector as the search saw it (z ∈ [0, 1]ⁿ of a fitness method, w of a
step-based one). It is rolled out by the run's own :class:`~mpjax.host.train.Problem`
(:func:`tasks.experiments.train.make_problem`): ``Problem.make_rollout(E)(key, θ)``, the E
episodes, with ``record="full"``, whose mean cost ``Problem.make_fitness(E)(key, θ[None])`` is
(the closed-loop policies of the one rollout loop; a PMP's planned controller; a motion-template
sequence through the SMDP executor). Episode keys: ``episode_keys(PRNGKey(seed), E)``, as
for the built-in policies.
"""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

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
# A run directory of mpjax train


@dataclasses.dataclass(frozen=True)
class RunPolicy:
    """What :func:`load_run` read: the run's config (``TrainConfig``), θ and where it came from."""

    config: Any  # tasks.experiments.train.TrainConfig
    theta: np.ndarray
    source: str  # "best_x" or "mean"
    trial: int | None
    iteration: int
    run_dir: Path

    @property
    def task(self) -> str:
        return str(self.config.task)

    @property
    def overrides(self) -> dict:
        return dict(self.config.task_set)

    @property
    def representation(self) -> str:
        return str(self.config.representation)


def _find(tree: Any, name: str) -> Any:
    """The first leaf called ``name`` at any depth of a nested dict (key order), else None."""
    if not isinstance(tree, dict):
        return None
    if name in tree and not isinstance(tree[name], dict):
        return tree[name]
    for key in sorted(tree):
        found = _find(tree[key], name)
        if found is not None:
            return found
    return None


def load_run(run_dir: str | Path, trial: int | None = None) -> RunPolicy:
    """Read a run directory's config and θ (module docstring: what is accepted).

    Raises:
      ValueError: no ``config.json`` or checkpoint, a config that is not an ``mpjax train``
        config (no or an unknown ``representation``, or one :func:`~tasks.experiments.train.resolve`
        refuses), a state without ``best_x`` or ``mean``, a ``trial`` out of range.
    """
    from mpjax.host import runloop
    from tasks.experiments import train

    run_dir = Path(run_dir)
    config_path = run_dir / "config.json"
    if not config_path.is_file():
        raise ValueError(f"policy={str(run_dir)!r}: not zero, random or a run directory (no {config_path.name})")
    try:
        values = json.loads(config_path.read_text())
    except ValueError as err:
        raise ValueError(f"policy={str(run_dir)!r}: its config.json is not valid JSON ({err})") from None
    rep = values.get("representation") if isinstance(values, dict) else None
    if rep not in train.REPRESENTATIONS:
        raise ValueError(
            f"policy={str(run_dir)!r}: its config.json has representation={rep!r}; render shows runs of "
            f"`mpjax train` with representation {', '.join(train.REPRESENTATIONS)}"
        )
    try:
        config = train.resolve(values)
    except ValueError as err:
        raise ValueError(f"policy={str(run_dir)!r}: its config.json is not a valid mpjax train config: {err}") from None
    ckpt = runloop.Checkpointer(run_dir / "checkpoints")
    try:
        if ckpt.latest() is None:
            raise ValueError(f"policy={str(run_dir)!r}: no checkpoint in {ckpt.directory}")
        payload, _ = ckpt.restore_raw()
    finally:
        ckpt.close()
    state = payload["state"]
    source = "best_x" if _find(state, "best_x") is not None else "mean"
    theta = _find(state, source)
    if theta is None:
        raise ValueError(f"policy={str(run_dir)!r}: its checkpoint's state has no best_x or mean")
    theta = np.asarray(theta)
    chosen = None
    if theta.ndim == 2:
        n_trials = theta.shape[0]
        if trial is None:
            best_f = _find(state, "best_f")
            f = np.asarray(best_f, float) if best_f is not None else np.zeros(n_trials)
            f = np.where(np.isfinite(f), f, np.inf) if f.shape == (n_trials,) else np.zeros(n_trials)
            chosen = int(np.argmin(f))
        elif not 0 <= trial < n_trials:
            raise ValueError(f"trial={trial!r}: allowed is 0..{n_trials - 1} (the run has {n_trials} trials)")
        else:
            chosen = int(trial)
        theta = theta[chosen]
    elif theta.ndim != 1:
        raise ValueError(f"policy={str(run_dir)!r}: its {source} has shape {theta.shape}: allowed are (n,), (R, n)")
    elif trial not in (None, 0):
        raise ValueError(f"trial={trial!r}: the run has one search (allowed: 0)")
    return RunPolicy(
        config=config,
        theta=theta,
        source=source,
        trial=chosen,
        iteration=int(payload["iteration"]),
        run_dir=run_dir,
    )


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


# the jitted rollouts of this process, keyed by the run's identity and the episode count: a second
# picture of the same run (another suffix, another seed) compiles nothing new
_RUN_ROLLOUTS: dict[str, Callable] = {}


def record_run(config: Any, theta: Any, *, task: Task | None = None, episodes: int = 1, seed: int = 0) -> Recording:
    """Roll out ``episodes`` episodes (keys from ``seed``) of θ (n,) of an ``mpjax train``
    config (a ``TrainConfig``; ``task``: its task, built once by the caller) through the run's
    own problem, ``Problem.make_rollout`` (module docstring), in one call.

    Raises:
      ValueError: the config's representation has no rollout to show (``make_rollout`` None).
    """
    from tasks.experiments import train

    key = json.dumps({"identity": config.identity(), "episodes": episodes}, sort_keys=True)
    if key not in _RUN_ROLLOUTS:
        problem = train.make_problem(config, task)
        if problem.make_rollout is None:
            raise ValueError(
                f"representation={config.representation!r}: its problem has no rollout that render can show"
            )
        _RUN_ROLLOUTS[key] = jax.jit(problem.make_rollout(episodes))
    rollout = _RUN_ROLLOUTS[key]
    traj = jax.block_until_ready(rollout(jax.random.PRNGKey(seed), jnp.asarray(theta)))
    dt = float((task or train.make_task(config)).spec.dt)
    return recording(traj, dt)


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


def resolve_policy(policy: str, task_name: str | None, trial: int | None = None) -> tuple[str, dict, Any]:
    """``(task name, task overrides from the run, (policy, params, label, info))`` of ``policy``:
    a built-in name for ``task_name``, or a run directory (whose task is used; ``task_name``,
    when given, must be it)."""
    if policy in policies.BUILTIN:
        if task_name is None:
            raise ValueError(f"policy={policy!r} needs a task")
        return task_name, {}, None
    run = load_run(policy, trial=trial)
    if task_name is not None and task_name != run.task:
        raise ValueError(f"policy={policy!r} is a run of task {run.task!r}, not {task_name!r}")
    return run.task, run.overrides, run


def render_task(
    out: str | Path,
    name: str | None,
    *,
    policy: str = "zero",
    overrides: dict | None = None,
    episodes: int | None = None,
    seed: int = 0,
    trial: int | None = None,
    width: int = 320,
    height: int = 240,
    fps: float = 20.0,
    camera: render.Camera | str | int | None = None,
) -> dict[str, Any]:
    """Roll out and write ``out`` (module docstring). ``name``: the task (None: the run
    directory's); ``overrides``: task overrides on top of the run's; ``episodes``: default 1
    for a video or HTML view (episode 0 is shown), 10 for a PNG.

    Returns:
      ``{"task", "policy", "paths", "backend": "egl" | "osmesa" | "glfw" | "html" | "matplotlib",
      "frames": F (video frames, HTML poses or plotted steps of episode 0), "episodes",
      "returns": [...], "length": [...], "note", "run": {…} (a run directory's θ source, trial,
      iteration)}``.
    """
    out = Path(out)
    task_name, run_overrides, run = resolve_policy(policy, name, trial)
    check_args(task_name, out, episodes=episodes, width=width, height=height, fps=fps)
    merged = {**run_overrides, **(overrides or {})}
    suffix = out.suffix.lower()
    n_episodes = episodes if episodes is not None else (10 if suffix == ".png" else 1)
    if run is None:
        task = registry.make(task_name, **merged)
        label = policy
    else:
        from tasks.experiments import train

        run_config = dataclasses.replace(run.config, task_set=merged)
        task = train.make_task(run_config)  # as the run built it (list-valued overrides as tuples)
        label = f"{run.representation} θ from {run.run_dir} ({run.source}, iteration {run.iteration})"
    model = picture_model(task_name, merged) if suffix != ".png" else None
    if model is not None and camera is not None and not isinstance(camera, render.Camera):
        render.check_camera(model, camera)  # a named camera: is it there? (before the rollout)
    if run is None:
        rec = record(task, *policies.builtin(policy, task), episodes=n_episodes, seed=seed)
    else:
        rec = record_run(run_config, run.theta, task=task, episodes=n_episodes, seed=seed)
    summary: dict[str, Any] = {
        "task": task_name,
        "policy": label,
        "episodes": n_episodes,
        "returns": [float(r) for r in rec.returns],
        "length": [int(v) for v in rec.length],
        "note": "",
    }
    if run is not None:
        summary["run"] = {"source": run.source, "trial": run.trial, "iteration": run.iteration}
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
    "RunPolicy",
    "chain_points",
    "check_args",
    "has_mjcf",
    "load_run",
    "mjcf_text",
    "picture_model",
    "record",
    "record_run",
    "recording",
    "render_task",
    "resolve_policy",
]
