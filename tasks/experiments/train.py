"""``mpjax train``: a task × a movement representation × a search method, from a typed config.

Not a reproduction (nothing is registered with ``mpjax reproduce``): this module builds the
:class:`mpjax.host.train.Problem` of a representation on a task and runs it through
:mod:`mpjax.host.train` (the one-compiled-call generation, vmapped over the trials, iterated by
:mod:`mpjax.host.runloop`). It sits beside the reproductions because it reuses their task set-ups
(the thesis' DMP presets, the PMP problems of Ch. 8, the motion-template settings of Ch. 7).

Representations (n = search dimension; O, A observation and action sizes; D DoFs):

* ``linear`` — linear feedback a = K o + k (:func:`mpjax.policies.linear`) on **every** task;
  w = [K_1, k_1, …, K_A, k_A] (row a of K, then k_a), n = A (O + 1); box K ∈ [−g, g],
  k ∈ the action bounds (± ``offset_bound`` where unbounded). The policy is linear in w, so the
  step-based methods (REINFORCE, eNAC, PoWER, PI²) run it as a linear-Gaussian policy with
  features F_t = I_A ⊗ [o_tᵀ, 1] (:class:`mpjax.search.step_based.LinearFeedbackFeatures`).
* ``dmp`` — the thesis Ch. 8 DMP baseline (:mod:`mpjax.planning.dmp_baseline`, presets
  ``tasks/dmp_presets.py``) on ``via-point`` and ``balance-4link``: fitness methods search
  θ = [w, k_pos, k_vel] normalised to Table 8.3's box; step-based methods the weights w with the
  gains fixed (the thesis' DMP-PI²).
* ``pmp`` — planning movement primitives (:mod:`mpjax.planning.pmp`, AICO-planned) on
  ``via-point`` and ``balance-4link`` (the set-ups of ``pmp-via-point`` / ``pmp-balance4``);
  fitness methods only (θ parametrises a cost, not the actions).
* ``templates`` — a fixed motion-template sequence (:func:`mpjax.primitives.smdp.fixed_schedule`)
  whose template parameters are searched inside the Ch. 7 learner's boxes (the settings of
  ``mt-rl``), on ``pendulum-swingup``, ``double-pendulum-swingup`` and ``balance-2link``;
  fitness methods only.

Each problem also gives ``make_rollout(E)(key, θ)``: the E episodes (``record="full"``) that
``make_fitness(E)`` scores for one θ — the closed-loop policy of the one rollout loop (linear,
dmp), the PMP's planned controller, the template sequence through the SMDP executor. It is what
``mpjax render TASK --policy RUN_DIR`` rolls out (:mod:`tasks.experiments.train_runs` reads the
run directory, :mod:`tasks.task_render` draws): this module is the one place that turns a task,
a representation config and θ into a rollout.

Fitness problems search z ∈ [0, 1]ⁿ (the box normalised, thesis §8.5), and ``exploration_rate``
is σ₀ of the methods that have one (CMA-ES, CEM, PGPE, RWR) unless ``method_params`` sets
``sigma0``. Step-based problems search w itself; their exploration std is ``exploration_rate``
times the width of w's box.

Config (:class:`TrainConfig`, typed dataclasses; :func:`default_config` gives the per-task
defaults, the mujoco_playground ``default_config()`` habit). A config file (JSON or TOML) and
``--set key=value`` overrides (dotted for the nested parts: ``dmp.centers=time``,
``method_params.sigma0=0.3``, ``task_set.horizon=20``) are applied on top by :func:`resolve`.
Chosen where nothing fixes it: ``chunk`` = 10 generations per compiled call and checkpoint
period 1 iteration; generations are run in whole chunks (⌈G / C⌉ iterations).
"""

from __future__ import annotations

import dataclasses
import json
import math
import typing
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from mpjax import policies
from mpjax import rollout as ro
from mpjax.host import train as host_train
from mpjax.params import make_box
from mpjax.search import base, step_based
from mpjax.types import Key, Task

REPRESENTATIONS = ("linear", "dmp", "pmp", "templates")
# the tasks each representation has a set-up for ("*": every registered task)
SUPPORTED: dict[str, tuple[str, ...]] = {
    "linear": ("*",),
    "dmp": ("via-point", "balance-4link"),
    "pmp": ("via-point", "balance-4link"),
    "templates": ("pendulum-swingup", "double-pendulum-swingup", "balance-2link"),
}
STEP_BASED = ("linear", "dmp")  # linear in their parameters: the step-based methods fit
TEMPLATE_SEQUENCES = {
    "pendulum-swingup": ("m0", "m3", "m4", "m5"),
    "double-pendulum-swingup": ("m0", "m3", "m4", "m5"),
    "balance-2link": ("m1", "m0"),
}


# A smoke-sized run (the scripts' --quick and the tests): 2 trials × 4 generations of 6 samples,
# 2 generations per compiled call, 4 evaluation episodes, and short episodes where a task allows
QUICK: dict[str, Any] = {
    "trials": 2,
    "generations": 4,
    "chunk": 2,
    "popsize": 6,
    "rollouts_per_sample": 1,
    "output.eval_episodes": 4,
    "output.progress": False,
}
QUICK_TASK_SET: dict[str, dict[str, Any]] = {
    "via-point": {"horizon": 10, "via_time": 0.05},
    "balance-4link": {"horizon": 20},
    "balance-2link": {"horizon": 20},
    "pendulum-swingup": {"horizon": 20},
}


def quick_overrides(task: str) -> dict[str, Any]:
    """:data:`QUICK` with the task's short episodes (dotted ``task_set.*`` keys, as ``--set`` takes them)."""
    return {**QUICK, **{f"task_set.{k}": v for k, v in QUICK_TASK_SET.get(task, {}).items()}}


# ---------------------------------------------------------------------------------------------
# The config


@dataclasses.dataclass(frozen=True)
class LinearConfig:
    """a = K o + k: K ∈ [−gain_bound, gain_bound]; k ∈ the action box, ±offset_bound where unbounded."""

    gain_bound: float = 10.0
    offset_bound: float = 1.0


@dataclasses.dataclass(frozen=True)
class DMPConfig:
    """The DMP baseline: basis-centre placement (``"phase"``, the thesis, or ``"time"``)."""

    centers: str = "phase"


@dataclasses.dataclass(frozen=True)
class PMPConfig:
    """The PMP's planner: AICO iterations per plan."""

    aico_iterations: int = 50


@dataclasses.dataclass(frozen=True)
class TemplatesConfig:
    """The motion-template sequence (template names of the task's library, in order)."""

    sequence: tuple[str, ...] = ()


@dataclasses.dataclass(frozen=True)
class OutputConfig:
    """Where and how a run reports (not part of a run's identity: may change on resume).

    Attributes:
      run_dir: the run directory ("" : ``runs/train/TASK-REPRESENTATION-METHOD``).
      checkpoint_every: checkpoint period in iterations (0: only at the end... never).
      eval_episodes: episodes per evaluated policy (the best sample and the centre of each trial).
      tensorboard: write TensorBoard event files (``RUN_DIR/tensorboard``).
      wandb: log to Weights & Biases (needs ``pip install wandb``); ``wandb_project`` names the project.
      progress: show the progress bar.
    """

    run_dir: str = ""
    checkpoint_every: int = 1
    eval_episodes: int = 100
    tensorboard: bool = True
    wandb: bool = False
    wandb_project: str = "mpjax"
    progress: bool = True


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """Everything ``mpjax train`` runs (module docstring).

    Attributes:
      task: a registered task (``mpjax tasks``).
      representation: one of :data:`REPRESENTATIONS`.
      method: a method of :data:`mpjax.search.METHODS`.
      trials: independent searches, vmapped in one call.
      generations: generations per trial (a resumed run continues to this number).
      chunk: generations per compiled call (one run-loop iteration, one JSONL line).
      seed: the run's seed (trial i's initial state and the generations' keys derive from it).
      popsize: λ (0: the method's default).
      rollouts_per_sample: episodes averaged into one fitness (fitness methods).
      exploration_rate: σ₀ on the normalised box (fitness methods), or the exploration std of
        w relative to its box width (step-based methods).
      task_set: task config/parameter overrides (as ``mpjax rollout --set``).
      method_params: the method's Params fields (``sigma0``, ``learning_rate``, ``h``, ...).
      method_config: the method's further Config fields (``active``, ``elite_fraction``, ...).
      linear, dmp, pmp, templates: the representations' settings.
      output: :class:`OutputConfig`.
    """

    task: str = "via-point"
    representation: str = "dmp"
    method: str = "cmaes"
    trials: int = 4
    generations: int = 100
    chunk: int = 10
    seed: int = 0
    popsize: int = 0
    rollouts_per_sample: int = 1
    exploration_rate: float = 0.1
    task_set: dict = dataclasses.field(default_factory=dict)
    method_params: dict = dataclasses.field(default_factory=dict)
    method_config: dict = dataclasses.field(default_factory=dict)
    linear: LinearConfig = LinearConfig()
    dmp: DMPConfig = DMPConfig()
    pmp: PMPConfig = PMPConfig()
    templates: TemplatesConfig = TemplatesConfig()
    output: OutputConfig = OutputConfig()

    def identity(self) -> dict:
        """The part of the config a resumed run must share (stored with every checkpoint):
        everything but ``generations`` (a run may be extended) and ``output``."""
        out = to_dict(self)
        out.pop("generations")
        out.pop("output")
        return out

    @property
    def iterations(self) -> int:
        return -(-self.generations // self.chunk)

    def run_dir(self) -> Path:
        name = f"{self.task}-{self.representation}-{self.method}"
        return Path(self.output.run_dir) if self.output.run_dir else Path("runs") / "train" / name


def to_dict(config: Any) -> dict:
    """A config dataclass as a JSON-ready dict (tuples as lists)."""
    return json.loads(json.dumps(dataclasses.asdict(config)))


def default_config(task: str = "via-point", representation: str = "dmp", method: str = "cmaes") -> TrainConfig:
    """The defaults of ``representation`` on ``task`` learned by ``method`` (thesis values where
    it has them: §8.5's exploration rates — via-point DMP 0.05, balancing DMP and PMP 0.1; the
    noisy via-point task averages 20 rollouts per evaluation, Fig. 8.4)."""
    rate = {"dmp": 0.05 if task == "via-point" else 0.1, "pmp": 0.1, "templates": 0.25, "linear": 0.2}
    rollouts = 20 if task == "via-point" and representation in ("dmp", "pmp") else 1
    task_set: dict = {}
    if representation == "templates":
        task_set = {"reward": "ch7"} if task == "balance-2link" else {"start": "bottom"}
    return TrainConfig(
        task=task,
        representation=representation,
        method=method,
        exploration_rate=rate.get(representation, 0.1),
        rollouts_per_sample=rollouts,
        task_set=task_set,
        templates=TemplatesConfig(sequence=TEMPLATE_SEQUENCES.get(task, ())),
    )


# ---------------------------------------------------------------------------------------------
# Resolving a config file and --set overrides


def load_file(path: str | Path) -> dict:
    """A config file as a dict: ``.json`` or ``.toml``.

    Raises:
      ValueError: another suffix, a file that cannot be read or parsed, or not a table/object.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".json", ".toml"):
        raise ValueError(f"--config={str(path)!r}: allowed are .json and .toml files")
    try:
        text = path.read_text()
    except OSError as err:
        raise ValueError(f"--config={str(path)!r}: cannot read it ({err.strerror or err})") from None
    try:
        if suffix == ".json":
            data = json.loads(text)
        else:
            import tomllib

            data = tomllib.loads(text)
    except ValueError as err:  # json.JSONDecodeError and tomllib.TOMLDecodeError are ValueErrors
        raise ValueError(f"--config={str(path)!r}: not valid {suffix[1:].upper()} ({err})") from None
    if not isinstance(data, dict):
        raise ValueError(f"--config={str(path)!r}: must hold a table of keys, got {type(data).__name__}")
    return data


def _nest(overrides: Mapping[str, Any]) -> dict:
    """``{"dmp.centers": "time"}`` → ``{"dmp": {"centers": "time"}}`` (free-form dicts stay dotted below)."""
    out: dict = {}
    for key, value in overrides.items():
        head, _, rest = key.partition(".")
        if rest:
            out.setdefault(head, {})
            if not isinstance(out[head], dict):
                raise ValueError(f"--set {key}: {head!r} was set to a value and cannot take sub-keys")
            out[head][rest] = value
        else:
            out[key] = value
    return out


def _merge(low: dict, high: dict) -> dict:
    out = dict(low)
    for key, value in high.items():
        out[key] = _merge(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


def _check_value(path: str, value: Any, kind: Any) -> Any:
    """``value`` as the field type ``kind`` (int, float, bool, str, tuple[str, ...], dict); ValueError otherwise."""
    if kind is bool:
        if not isinstance(value, bool):
            raise ValueError(f"{path}={value!r}: allowed are true and false")
        return value
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"{path}={value!r}: allowed is an integer")
        return value
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise ValueError(f"{path}={value!r}: allowed is a finite number")
        return float(value)
    if kind is str:
        if not isinstance(value, str):
            raise ValueError(f"{path}={value!r}: allowed is a string")
        return value
    if kind is dict:
        if not isinstance(value, dict):
            raise ValueError(f"{path}={value!r}: allowed is a table of keys (or dotted --set {path}.KEY=VALUE)")
        return dict(value)
    if typing.get_origin(kind) is tuple:
        if isinstance(value, str):
            value = [v for v in value.split(",") if v]
        if not isinstance(value, list | tuple) or not all(isinstance(v, str) for v in value):
            raise ValueError(f"{path}={value!r}: allowed is a list of strings")
        return tuple(value)
    raise AssertionError(f"unhandled config type {kind!r}")


def _apply(config: Any, changes: Mapping[str, Any], prefix: str = "") -> Any:
    """``config`` (a dataclass) with ``changes`` (nested dicts) applied, every key and value checked."""
    hints = typing.get_type_hints(type(config))
    names = [f.name for f in dataclasses.fields(config)]
    updates = {}
    for key, value in changes.items():
        path = f"{prefix}{key}"
        if key not in names:
            raise ValueError(
                f"unknown config key {path!r}; valid keys{' of ' + prefix[:-1] if prefix else ''}: {', '.join(names)}"
            )
        kind = hints[key]
        if dataclasses.is_dataclass(kind):
            if not isinstance(value, dict):
                fields = ", ".join(f"{path}.{f.name}" for f in dataclasses.fields(kind))
                raise ValueError(f"{path}={value!r}: is a section; set its keys: {fields}")
            updates[key] = _apply(getattr(config, key), value, f"{path}.")
        elif kind is dict:
            updates[key] = {**getattr(config, key), **_check_value(path, value, dict)}
        else:
            updates[key] = _check_value(path, value, kind)
    return dataclasses.replace(config, **updates)


def resolve(file_values: Mapping[str, Any] | None = None, overrides: Mapping[str, Any] | None = None) -> TrainConfig:
    """The run's config: :func:`default_config` of the chosen task, representation and method,
    then the config file's values, then the ``--set`` overrides (dotted keys), each checked.

    Raises:
      ValueError: an unknown key, a value of the wrong type, or an invalid choice
        (:func:`check`), naming the key, the value and what is allowed.
    """
    merged = _merge(dict(file_values or {}), _nest(dict(overrides or {})))
    top = TrainConfig()
    choice = {k: _check_value(k, merged.get(k, getattr(top, k)), str) for k in ("task", "representation", "method")}
    config = _apply(default_config(**choice), merged)
    check(config)
    return config


def check(config: TrainConfig) -> None:
    """Raise ``ValueError`` for a config that cannot run (bad counts, unknown names, a
    representation the task has no set-up for, a method the representation cannot feed)."""
    from mpjax._checks import check_int
    from tasks import registry

    for name, minimum in (("trials", 1), ("generations", 1), ("chunk", 1), ("popsize", 0), ("rollouts_per_sample", 1)):
        check_int(name, getattr(config, name), minimum)
    check_int("seed", config.seed, 0, 2**32 - 1)
    check_int("output.checkpoint_every", config.output.checkpoint_every, 0)
    check_int("output.eval_episodes", config.output.eval_episodes, 1)
    check_int("pmp.aico_iterations", config.pmp.aico_iterations, 1)
    if not config.exploration_rate > 0:
        raise ValueError(f"exploration_rate={config.exploration_rate!r}: allowed is a number > 0")
    for name in ("gain_bound", "offset_bound"):
        if not getattr(config.linear, name) > 0:
            raise ValueError(f"linear.{name}={getattr(config.linear, name)!r}: allowed is a number > 0")
    registry.entry(config.task)  # ValueError listing the tasks
    if config.representation not in REPRESENTATIONS:
        raise ValueError(
            f"representation={config.representation!r} is not known; allowed: {', '.join(REPRESENTATIONS)}"
        )
    method = base.METHODS.get(config.method)  # ValueError listing the methods
    supported = SUPPORTED[config.representation]
    if "*" not in supported and config.task not in supported:
        raise ValueError(
            f"representation={config.representation!r} has no set-up for task={config.task!r}; combinations: "
            + combinations()
        )
    if method.evaluation is base.Evaluation.ROLLOUTS and config.representation not in STEP_BASED:
        fitness = [n for n in base.METHODS.names() if base.METHODS.get(n).evaluation is base.Evaluation.FITNESS]
        raise ValueError(
            f"method={config.method!r} is step-based (it learns from per-step rollout records) and needs a "
            f"representation linear in its parameters ({' or '.join(STEP_BASED)}); "
            f"representation={config.representation!r} works with {', '.join(fitness)}"
        )


def combinations() -> str:
    """The representation × task table as one line."""
    parts = [f"{r}: {'every task' if s == ('*',) else ', '.join(s)}" for r, s in SUPPORTED.items()]
    return "; ".join(parts) + f" (step-based methods: {', '.join(STEP_BASED)} only)"


# ---------------------------------------------------------------------------------------------
# The problems


def _mean_cost(cost: jax.Array) -> jax.Array:
    """(λ, r) costs → (λ,) means; a NaN (non-finite episode) counts as +inf (ranked worst)."""
    return jnp.mean(jnp.where(jnp.isnan(cost), jnp.inf, cost), axis=1)


def _repeat_mean(
    fitness: Callable[[Key, jax.Array], jax.Array], episodes: int
) -> Callable[[Key, jax.Array], jax.Array]:
    """A one-episode-per-row fitness averaged over ``episodes`` episodes of each row."""

    def mean_fitness(key: Key, x: jax.Array) -> jax.Array:
        lam = x.shape[0]
        cost = fitness(key, jnp.repeat(x, episodes, axis=0)).reshape(lam, episodes)
        return _mean_cost(cost)

    return mean_fitness


def _first(rollouts: Callable[[Key, jax.Array], Any]) -> Callable[[Key, jax.Array], Any]:
    """``rollouts(key, X (λ, n)) -> tree (λ, …)`` as ``rollout(key, x (n,)) -> tree (…)`` (λ = 1)."""
    return lambda key, x: jax.tree.map(lambda a: a[0], rollouts(key, x[None]))


def _linear_problem(task: Task, config: TrainConfig, step: bool) -> host_train.Problem:
    spec = task.spec
    o, a = spec.obs_dim, spec.action_dim
    low_k, high_k = policies.uniform_params(task, config.linear.offset_bound)
    g = config.linear.gain_bound
    rows_low = np.concatenate([np.full((a, o), -g), np.asarray(low_k)[:, None]], axis=1)  # (A, O + 1)
    rows_high = np.concatenate([np.full((a, o), g), np.asarray(high_k)[:, None]], axis=1)
    dtype = task.action_low.dtype
    box = make_box(rows_low.ravel(), rows_high.ravel(), dtype=dtype)
    n = a * (o + 1)

    def split(w: jax.Array) -> tuple[jax.Array, jax.Array]:  # (λ, n) → K (λ, A, O), k (λ, A)
        rows = w.reshape(w.shape[0], a, o + 1)
        return rows[..., :o], rows[..., o]

    def rollouts_of(episodes: int, normalized: bool, record: ro.Record) -> Callable[[Key, jax.Array], Any]:
        def rollouts(key: Key, x: jax.Array) -> Any:  # (λ, n) → Trajectory (λ, episodes, …)
            lam = x.shape[0]
            w = box.from_unit(x) if normalized else x.astype(dtype)
            keys = ro.episode_keys(key, lam * episodes)
            keys = keys.reshape(lam, episodes, *keys.shape[1:])
            return ro.rollout_population(keys, task, policies.linear, split(w), record=record, mesh=None)

        return rollouts

    def fitness_of(episodes: int, normalized: bool) -> Callable[[Key, jax.Array], jax.Array]:
        rollouts = rollouts_of(episodes, normalized, "summary")
        return lambda key, x: _mean_cost(-rollouts(key, x).episode_return.astype(x.dtype))

    name = f"linear feedback on {spec.name}"
    if not step:
        return host_train.Problem(
            name=name,
            n=n,
            mean=np.full(n, 0.5, np.float32),
            evaluate=fitness_of(config.rollouts_per_sample, True),
            evaluation=base.Evaluation.FITNESS,
            bounds=base.make_bounds(0.0, 1.0, n=n),
            make_fitness=lambda e: fitness_of(e, True),
            rollouts_per_sample=config.rollouts_per_sample,
            horizon=spec.horizon,
            make_rollout=lambda e: _first(rollouts_of(e, True, "full")),
        )
    policy = step_based.LinearGaussianPolicy(
        features=step_based.LinearFeedbackFeatures(obs_dim=o, action_dim=a), noise="parameter", hold="episode"
    )
    sigma = config.exploration_rate * (rows_high - rows_low).ravel()
    aux = jnp.zeros((), dtype)
    return host_train.Problem(
        name=name,
        n=n,
        mean=((rows_low + rows_high) / 2).ravel().astype(np.float32),
        evaluate=step_based.make_evaluate(task, policy, aux, sigma),
        evaluation=base.Evaluation.ROLLOUTS,
        bounds=base.make_bounds(rows_low.ravel(), rows_high.ravel()),
        make_fitness=lambda e: fitness_of(e, False),
        horizon=spec.horizon,
        make_rollout=lambda e: _first(rollouts_of(e, False, "full")),
    )


def _dmp_problem(task: Task, config: TrainConfig, step: bool) -> host_train.Problem:
    from mpjax.planning import dmp_baseline as db
    from tasks import dmp_presets

    setup = dmp_presets.via_point_setup if config.task == "via-point" else dmp_presets.balance_4link_setup
    cfg, params = setup(task, centers=config.dmp.centers)
    name = f"DMP on {config.task}"
    horizon = task.spec.horizon
    if not step:
        return host_train.Problem(
            name=name,
            n=cfg.n_params,
            mean=np.asarray(db.initial_mean(cfg)),
            evaluate=db.make_evaluate(task, cfg, params, config.rollouts_per_sample),
            evaluation=base.Evaluation.FITNESS,
            bounds=db.search_bounds(cfg),
            make_fitness=lambda e: db.make_evaluate(task, cfg, params, e),
            rollouts_per_sample=config.rollouts_per_sample,
            horizon=horizon,
            # the episodes db.make_evaluate(…, e)(key, z[None]) scores (λ = 1: the same keys)
            make_rollout=lambda e: (
                lambda key, z: db.rollouts(
                    key, task, cfg, params, db.from_normalized(cfg, z), e, record="full", mesh=None
                )
            ),
        )
    sigma = db.pi2_sigma(cfg, min(config.exploration_rate, 1.0))
    aux = _STEP_AUX(cfg, params)  # the tracked DMP's features, once for learning and evaluation
    policy = db.pi2_policy(cfg)
    noise_free = step_based.make_fitness(task, policy, aux)
    noise_free_full = step_based.make_rollouts(task, policy, aux, record="full")
    return host_train.Problem(
        name=name,
        n=cfg.n_weights,
        mean=np.asarray(db.pi2_initial_mean(cfg)),
        evaluate=step_based.make_evaluate(task, policy, aux, sigma),  # db.make_pi2_evaluate with this aux
        evaluation=base.Evaluation.ROLLOUTS,
        bounds=db.weight_bounds(cfg),
        make_fitness=lambda e: _repeat_mean(noise_free, e),
        horizon=horizon,
        make_rollout=lambda e: lambda key, w: noise_free_full(key, jnp.repeat(w[None], e, axis=0)),
    )


def _step_aux(config: Any, params: Any) -> Any:
    from mpjax.planning import dmp_baseline as db

    return db.step_aux(config, params)


_STEP_AUX = jax.jit(_step_aux, static_argnums=0)  # one compiled call instead of an eager Jacobian


def _pmp_problem(task: Task, config: TrainConfig) -> host_train.Problem:
    from mpjax.planning import aico, pmp

    if config.task == "via-point":
        cfg = pmp.Config(n_state=2, n_control=1, n_steps=task.config.horizon, dt=task.config.dt)
        bounds = pmp.via_point_task_bounds(cfg)
        problem = pmp.Problem(
            x0=jnp.zeros(2), final_state=jnp.stack([task.params.final_goal, jnp.zeros(())]), limits=None
        )
        aico_params = aico.default_params(2)
        mean = np.full(cfg.n_search, 0.5, np.float32)
    else:
        from tasks.experiments import pmp_balance4

        cfg, bounds, _, problem, aico_params = pmp_balance4.setup(task)
        mean = np.asarray(pmp.to_normalized(cfg, bounds, pmp_balance4.initial_theta(cfg)))
    aico_config = aico.Config(max_iterations=config.pmp.aico_iterations)
    dynamics = lambda x, u: task.advance(task.derivative, x, u)  # noqa: E731  (the true model)

    def fitness_of(episodes: int) -> Callable[[Key, jax.Array], jax.Array]:
        ev = pmp.make_evaluate(task, cfg, bounds, aico_config, aico_params, dynamics, episodes)
        return lambda key, z: ev(key, z, problem)[0]

    def rollout_of(episodes: int) -> Callable[[Key, jax.Array], Any]:  # the plan's controller executed
        ev = pmp.make_evaluate(task, cfg, bounds, aico_config, aico_params, dynamics, episodes, record="full")
        return _first(lambda key, z: ev(key, z, problem)[2])

    return host_train.Problem(
        name=f"PMP on {config.task}",
        n=cfg.n_search,
        mean=mean,
        evaluate=fitness_of(config.rollouts_per_sample),
        evaluation=base.Evaluation.FITNESS,
        bounds=base.make_bounds(0.0, 1.0, n=cfg.n_search),
        make_fitness=fitness_of,
        rollouts_per_sample=config.rollouts_per_sample,
        horizon=task.spec.horizon,
        make_rollout=rollout_of,
    )


def _templates_problem(task: Task, config: TrainConfig) -> host_train.Problem:
    from mpjax.primitives import smdp
    from tasks.experiments import mt_rl

    setting = {
        "pendulum-swingup": lambda: mt_rl.SWINGUP,
        "double-pendulum-swingup": mt_rl._swingup2_setting,
        "balance-2link": mt_rl.balance_setting,
    }[config.task]()
    lib = setting.library
    sequence = config.templates.sequence
    if not sequence:
        raise ValueError(f"templates.sequence is empty; allowed: a list of the templates {', '.join(lib.names)}")
    idx = []
    for name in sequence:
        if name not in lib.names:
            raise ValueError(
                f"templates.sequence has {name!r}; allowed templates of {config.task}: {', '.join(lib.names)}"
            )
        idx.append(lib.index(name))
    sizes = [lib.param_sizes[i] for i in idx]
    low = np.concatenate([np.asarray(setting.low[i], np.float64) for i in idx])
    high = np.concatenate([np.asarray(setting.high[i], np.float64) for i in idx])
    mean0 = np.concatenate([np.asarray(setting.init_mean[i], np.float64) for i in idx])
    box = make_box(low, high, dtype=task.action_low.dtype)  # degenerate dimensions (low = high) allowed
    n, w_pad = len(low), lib.n_params
    exec_config = smdp.ExecutorConfig(max_segments=max(setting.max_segments, len(sequence)))
    templates = jnp.asarray(idx, jnp.int32)

    def schedule(z: jax.Array) -> smdp.Schedule:  # z (n,) in [0, 1] → the sequence's parameters
        w = box.from_unit(z[None])[0]
        rows, o = [], 0
        for k in sizes:
            rows.append(jnp.concatenate([w[o : o + k], jnp.zeros((w_pad - k,), w.dtype)]))
            o += k
        return smdp.Schedule(templates=templates, params=jnp.stack(rows))

    def episodes_of(episodes: int, record: str) -> Callable[[Key, jax.Array], Any]:
        run_config = dataclasses.replace(exec_config, record=record)

        def run(key: Key, z: jax.Array) -> Any:  # (λ, n) → Trajectory (λ · episodes, …), row-major
            sched = jax.vmap(schedule)(jnp.repeat(z, episodes, axis=0))
            keys = ro.episode_keys(key, z.shape[0] * episodes)
            ep = smdp.run_episodes(keys, task, lib, smdp.fixed_schedule, sched, params_batched=True, config=run_config)
            return ep.trajectory

        return run

    def fitness_of(episodes: int) -> Callable[[Key, jax.Array], jax.Array]:
        run = episodes_of(episodes, "summary")

        def fitness(key: Key, z: jax.Array) -> jax.Array:
            returns = run(key, z).episode_return.reshape(z.shape[0], episodes)
            return _mean_cost(-returns.astype(z.dtype))

        return fitness

    span = np.where(high > low, high - low, 1.0)
    return host_train.Problem(
        name=f"motion templates {'-'.join(sequence)} on {config.task}",
        n=n,
        mean=np.clip((mean0 - low) / span, 0.0, 1.0).astype(np.float32),
        evaluate=fitness_of(config.rollouts_per_sample),
        evaluation=base.Evaluation.FITNESS,
        bounds=base.make_bounds(0.0, 1.0, n=n),
        make_fitness=fitness_of,
        rollouts_per_sample=config.rollouts_per_sample,
        horizon=task.spec.horizon,
        make_rollout=lambda e: lambda key, z: episodes_of(e, "full")(key, z[None]),
    )


def make_task(config: TrainConfig) -> Task:
    from tasks import registry

    # push_links is a tuple of link indices (a JSON/TOML list here), as ``mpjax rollout --set`` reads it
    overrides = {k: tuple(v) if k == "push_links" and isinstance(v, list) else v for k, v in config.task_set.items()}
    return registry.make(config.task, **overrides)


def make_problem(config: TrainConfig, task: Task | None = None) -> host_train.Problem:
    """The :class:`~mpjax.host.train.Problem` of ``config`` (checked by :func:`check`)."""
    check(config)
    task = make_task(config) if task is None else task
    step = base.METHODS.get(config.method).evaluation is base.Evaluation.ROLLOUTS
    if config.representation == "linear":
        return _linear_problem(task, config, step)
    if config.representation == "dmp":
        return _dmp_problem(task, config, step)
    if config.representation == "pmp":
        return _pmp_problem(task, config)
    return _templates_problem(task, config)


def make_learner(config: TrainConfig, problem: host_train.Problem) -> host_train.Learner:
    """The method with ``config``'s popsize, Config fields and Params (``exploration_rate`` as σ₀
    of fitness methods that have one, unless ``method_params`` sets ``sigma0``)."""
    method = base.METHODS.get(config.method)
    config_fields = {f.name for f in dataclasses.fields(method.config)}
    method_config = dict(config.method_config)
    if "horizon" in config_fields and "horizon" not in method_config:  # PoWER's buffer: the rollouts' T
        method_config["horizon"] = problem.horizon
    params = dict(config.method_params)
    probe = method.default_params(method.config(n=problem.n, popsize=config.popsize or None, **method_config))
    if problem.evaluation is base.Evaluation.FITNESS and hasattr(probe, "sigma0"):
        params.setdefault("sigma0", config.exploration_rate)
    return host_train.make_learner(
        problem, config.method, popsize=config.popsize or None, method_config=method_config, method_params=params
    )


# Compiled set-ups of this process, keyed by the run's identity and evaluation size: a resumed
# or evaluated run of the same set-up in this process compiles nothing new (the tests' path).
_COMPILED: dict[str, host_train.Compiled] = {}


def compile_setup(config: TrainConfig) -> host_train.Compiled:
    """The problem, learner, jitted step and evaluation, and the initial carries of ``config``."""
    key = json.dumps({"identity": config.identity(), "eval": config.output.eval_episodes}, sort_keys=True)
    if key not in _COMPILED:
        problem = make_problem(config)
        learner = make_learner(config, problem)
        _COMPILED[key] = host_train.Compiled(
            problem=problem,
            learner=learner,
            step=host_train.make_step(problem, learner, config.trials, config.chunk),
            evaluate=host_train.make_eval(problem, learner, config.output.eval_episodes),
            carries0=host_train.init_carries(jax.random.PRNGKey(config.seed), problem, learner, config.trials),
        )
    return _COMPILED[key]


def run(config: TrainConfig, *, resume: bool = False, eval_only: bool = False):
    """Train (resume, or only evaluate) ``config`` in its run directory; returns
    ``(compiled, RunResult)``. Writes ``config.json`` (the resolved config; the run loop's
    identity copy is ``checkpoints/``), ``metrics.jsonl``, ``tensorboard/``, ``eval.json`` and,
    after training, ``learning_curve.png``."""
    from mpjax.host import runloop

    compiled = compile_setup(config)
    run_dir = config.run_dir()
    out = config.output
    options = runloop.RunOptions(
        run_dir=run_dir,
        iterations=config.iterations,
        checkpoint_every=out.checkpoint_every,
        resume=resume,
        eval_only=eval_only,
        progress=out.progress,
        tensorboard=out.tensorboard and not eval_only,
        wandb={"project": out.wandb_project, "name": run_dir.name} if out.wandb and not eval_only else None,
    )
    result = host_train.train(compiled, config.seed, options, config.identity())
    # the resolved config, all of it (the run loop wrote the identity part there)
    (Path(run_dir) / "config.json").write_text(json.dumps(to_dict(config), indent=2) + "\n")
    if not eval_only:
        title = f"{compiled.problem.name}: {config.method}, {config.trials} trials"
        host_train.plot_curve(result.history, config.trials, Path(run_dir) / "learning_curve.png", title)
    return compiled, result


def print_summary(config: TrainConfig, compiled: host_train.Compiled, result: Any) -> None:
    """The three closing lines of a ``scripts/train_*.py`` run: what ran, the evaluated best
    policies' costs (``eval.json``'s ``best_cost``), where the outputs are."""
    costs = result.eval_metrics or {}
    print(f"{compiled.problem.name}: {result.iteration * config.chunk} generations of {config.trials} trials")
    print(f"best policy per trial, mean cost over {config.output.eval_episodes} episodes: {costs['best_cost']}")
    print(f"outputs in {config.run_dir()}/ (metrics.jsonl, learning_curve.png, eval.json, tensorboard/)")


__all__ = [
    "QUICK",
    "REPRESENTATIONS",
    "SUPPORTED",
    "DMPConfig",
    "LinearConfig",
    "OutputConfig",
    "PMPConfig",
    "TemplatesConfig",
    "TrainConfig",
    "check",
    "combinations",
    "compile_setup",
    "default_config",
    "load_file",
    "make_learner",
    "make_problem",
    "print_summary",
    "quick_overrides",
    "resolve",
    "run",
]
