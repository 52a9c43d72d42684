"""A run directory of ``mpjax train`` as a policy to show (``mpjax render TASK --policy RUN_DIR``).

:func:`load_run` reads a run directory; its :class:`RunPolicy` is a
:class:`tasks.task_render.RunSource` (``render_task(out, None, policy=load_run(RUN_DIR))``). It sits
with :mod:`tasks.experiments.train` because the rollout is the training problem's own: nothing
here builds a policy. What is read:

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

:func:`resolve_policy` is what the command does with ``--policy``: a built-in name stays a
name, anything else is read as a run directory (whose task the command's must be).
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from mpjax import policies
from mpjax.host import runloop
from mpjax.types import Task
from tasks import task_render
from tasks.experiments import train


@dataclasses.dataclass(frozen=True)
class RunPolicy:
    """What :func:`load_run` read: the run's config (``TrainConfig``), θ and where it came from."""

    config: train.TrainConfig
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

    @property
    def label(self) -> str:
        return f"{self.representation} θ from {self.run_dir} ({self.source}, iteration {self.iteration})"

    @property
    def info(self) -> dict:
        return {"source": self.source, "trial": self.trial, "iteration": self.iteration}

    def record(self, overrides: dict, episodes: int, seed: int) -> tuple[Task, task_render.Recording]:
        """:class:`tasks.task_render.RunSource`: θ on the run's task with ``overrides`` on top."""
        config = dataclasses.replace(self.config, task_set={**self.config.task_set, **overrides})
        task = train.make_task(config)  # as the run built it (list-valued overrides as tuples)
        return task, record_run(config, self.theta, task=task, episodes=episodes, seed=seed)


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


# the jitted rollouts of this process, keyed by the run's identity and the episode count: a second
# picture of the same run (another suffix, another seed) compiles nothing new
_RUN_ROLLOUTS: dict[str, Callable] = {}


def record_run(
    config: Any, theta: Any, *, task: Task | None = None, episodes: int = 1, seed: int = 0
) -> task_render.Recording:
    """Roll out ``episodes`` episodes (keys from ``seed``) of θ (n,) of an ``mpjax train``
    config (a ``TrainConfig``; ``task``: its task, built once by the caller) through the run's
    own problem, ``Problem.make_rollout`` (module docstring), in one call.

    Raises:
      ValueError: the config's representation has no rollout to show (``make_rollout`` None).
    """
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
    return task_render.recording(traj, dt)


def resolve_policy(policy: str, task_name: str | None, trial: int | None = None) -> tuple[str, str | RunPolicy]:
    """``(task name, policy)`` of ``--policy``: a built-in name for ``task_name``, or the
    :class:`RunPolicy` of a run directory (whose task is used; ``task_name``, when given, must be it).

    Raises:
      ValueError: a built-in policy without a task, a run of another task, what :func:`load_run` raises.
    """
    if policy in policies.BUILTIN:
        if task_name is None:
            raise ValueError(f"policy={policy!r} needs a task")
        return task_name, policy
    run = load_run(policy, trial=trial)
    if task_name is not None and task_name != run.task:
        raise ValueError(f"policy={policy!r} is a run of task {run.task!r}, not {task_name!r}")
    return run.task, run


__all__ = ["RunPolicy", "load_run", "record_run", "resolve_policy"]
