"""The ``mpjax`` command.

    mpjax tasks [--json]                                 list registered tasks
    mpjax tasks NAME [--set KEY=VALUE] [--json]          every constant of one task
    mpjax rollout TASK --episodes N [--policy zero|random] [--set KEY=VALUE ...] [--json]
    mpjax train [--config FILE.json|.toml] [--task T] [--representation R] [--method M] [--trials N]
                [--generations G] [--seed S] [--set KEY=VALUE ...] [--run-dir DIR] [--resume | --eval-only]
    mpjax train --list                                   representation × task combinations, methods
    mpjax reproduce NAME [--quick] [--trials N] [--seed S] [--out DIR] [--partial] [--backend analytic|mjx]
    mpjax reproduce --list
    mpjax bench NAME [--quick] [--json FILE] [--write-md]
    mpjax bench --list | --write-md
    mpjax demo [--quick] [--all-mjx] [--out DIR] [--episodes N]   the main job (``make demo``)
    mpjax render TASK [--policy zero|random|RUN_DIR] [--episodes N] [--trial R] [--set KEY=VALUE ...]
                      [--seed S] [--out PATH.gif|.mp4|.html|.png] [--width W] [--height H] [--fps F] [--camera ...]
    mpjax render grasp [--object box] [--grasp I] [--seed S] [--counterfactual | --pair]
                       [--out PATH.gif|.mp4|.html] [--width W] [--height H] [--fps F] [--camera ...]

Every bad argument (an unknown task, experiment, benchmark or policy name, a count below one, a
seed outside [0, 2³² − 1], a malformed or non-finite ``--set``, an output folder that cannot be
created or written) exits with status 2 and one line on stderr naming the argument, its value
and what is allowed, before any work starts. User runs write under ``runs/`` by default;
``reproduce`` and ``demo`` write everything, run checkpoints included, under ``--out``.
One process at a time per run folder (and per ``reproduce --out``): a second one exits with
status 2 and one line naming the owner's pid (:class:`mpjax.host.runloop.RunLock`); a full disk
is one line, status 2, the last good checkpoint intact.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Any, NoReturn

from mpjax.host import jsonio

DEFAULT_RUNS = Path("runs")
COMMITTED_REPRODUCTIONS = Path("results") / "reproduce"  # the reproductions committed with a checkout
MAX_SEED = 2**32 - 1  # jax.random.PRNGKey keeps the low 32 bits: 2³² would repeat seed 0's key


class CliError(Exception):
    """A user error: printed without a traceback, exit status 2."""


class _Parser(argparse.ArgumentParser):
    """argparse with its usage errors on one line (the program, the argument, the problem)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _check_int(flag: str, value: Any, minimum: int, maximum: int | None = None) -> None:
    from mpjax._checks import check_int

    try:
        check_int(flag, value, minimum, maximum)
    except ValueError as err:
        raise CliError(str(err)) from None


def _output_folder(flag: str, path: str | os.PathLike) -> Path:
    """``path`` as a folder the command can write into, created now (before any work starts)."""
    if not str(path).strip():
        raise CliError(f"{flag}={str(path)!r}: must name a folder")
    folder = Path(os.path.normpath(path))  # "sub/../out": make out, not an empty sub/ beside it
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise CliError(f"{flag}={str(path)!r}: cannot create this folder ({err.strerror or err})") from None
    if not os.access(folder, os.W_OK | os.X_OK):
        raise CliError(f"{flag}={str(path)!r}: this folder is not writable")
    return folder


def _output_file(flag: str, path: str) -> Path:
    """``path`` as a file the command can write (its folder created now); not an existing folder."""
    if not path.strip():
        raise CliError(f"{flag}={path!r}: must name a file")
    target = Path(os.path.normpath(path))
    if target.is_dir() or path.endswith(("/", os.sep)):
        raise CliError(f"{flag}={path!r}: is a folder; allowed: a file path")
    _output_folder(flag, target.parent)
    return target


def _console():
    from rich.console import Console

    return Console()


# ``nan``/``inf`` as Python spells them are numbers (JSON only reads NaN, Infinity): a config
# check then refuses them as non-finite numbers rather than as strings
_NONFINITE = {"nan": math.nan, "+nan": math.nan, "-nan": math.nan, "inf": math.inf, "+inf": math.inf, "-inf": -math.inf}


def _parse_value(text: str) -> Any:
    if text.strip().lower() in _NONFINITE:
        return _NONFINITE[text.strip().lower()]
    try:
        return json.loads(text)
    except (json.JSONDecodeError, RecursionError):
        return text


def _parse_overrides(items: list[str] | None) -> dict[str, Any]:
    out = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise CliError(f"--set {item!r}: expected KEY=VALUE")
        value = _parse_value(value)
        out[key] = tuple(value) if isinstance(value, list) and key == "push_links" else value
    return out


def _dump(obj: Any) -> str:
    return jsonio.dumps(obj, indent=2)


# ---------------------------------------------------------------------------------------
# tasks


def cmd_tasks(args: argparse.Namespace) -> int:
    from tasks import registry

    if args.name is not None:  # "" too: an unknown task, not the list
        constants = registry.entry(args.name).constants(**_parse_overrides(args.set))
        if args.json:
            print(_dump(constants))
            return 0
        from rich.table import Table

        table = Table(title=f"{args.name}: {registry.entry(args.name).description}")
        table.add_column("constant", no_wrap=True)
        table.add_column("value")
        for group in ("config", "params"):
            for key, value in constants[group].items():
                table.add_row(f"{group}.{key}", str(value))
        _console().print(table)
        return 0
    rows = []
    for name in registry.names():
        entry = registry.entry(name)
        try:
            spec = registry.make(name).spec
        except ImportError as err:  # an MJX task on a machine without mujoco
            print(f"mpjax tasks: skipping {name}: {err}", file=sys.stderr)
            continue
        rows.append(
            {
                "name": name,
                "state_dim": spec.state_dim,
                "obs_dim": spec.obs_dim,
                "action_dim": spec.action_dim,
                "context_dim": spec.context_dim,
                "dt": spec.dt,
                "horizon": spec.horizon,
                "backend": spec.backend,
                "description": entry.description,
            }
        )
    if args.json:
        print(_dump(rows))
        return 0
    from rich.markup import escape
    from rich.table import Table

    table = Table(title="mpjax tasks")
    table.add_column("name", no_wrap=True)
    for col in ("state", "action", "context", "dt", "horizon", "backend"):
        table.add_column(col, justify="right")
    table.add_column("description", ratio=1)
    for r in rows:
        table.add_row(
            r["name"],
            str(r["state_dim"]),
            str(r["action_dim"]),
            str(r["context_dim"]),
            f"{r['dt']:g}",
            str(r["horizon"]),
            r["backend"],
            escape(r["description"]),
        )
    _console().print(table)
    return 0


# ---------------------------------------------------------------------------------------
# rollout


def cmd_rollout(args: argparse.Namespace) -> int:
    import jax
    import numpy as np

    from mpjax import policies
    from mpjax import rollout as ro
    from tasks import registry

    _check_int("--episodes", args.episodes, 1)
    _check_int("--batch-size", args.batch_size, 1)
    _check_int("--seed", args.seed, 0, MAX_SEED)
    if args.policy not in policies.BUILTIN:  # before building the task (an MJX model takes seconds)
        raise CliError(f"unknown policy {args.policy!r}; valid policies: {', '.join(policies.BUILTIN)}")
    task = registry.make(args.task, **_parse_overrides(args.set))
    policy, params = policies.builtin(args.policy, task)
    chunk = min(args.episodes, args.batch_size)
    n_chunks = -(-args.episodes // chunk)
    key = jax.random.PRNGKey(args.seed)
    returns, lengths, terminated = [], [], []
    t_start = time.perf_counter()
    progress = None
    if n_chunks > 1 and not args.json:
        from rich.progress import Progress

        progress = Progress()
        progress.start()
        bar = progress.add_task(f"{args.task} rollouts", total=args.episodes)
    compile_s = 0.0
    try:
        for i in range(n_chunks):
            keys = ro.episode_keys(jax.random.fold_in(key, i), chunk)  # same size: no recompile
            t0 = time.perf_counter()
            out = jax.block_until_ready(ro.rollout_batch(keys, task, policy, params, record="summary"))
            if i == 0:
                compile_s = time.perf_counter() - t0
            take = min(chunk, args.episodes - i * chunk)
            returns.append(np.asarray(out.episode_return)[:take])
            lengths.append(np.asarray(out.length)[:take])
            terminated.append(np.asarray(out.terminated)[:take])
            if progress is not None:
                progress.update(bar, advance=take)
    finally:
        if progress is not None:
            progress.stop()
    wall = time.perf_counter() - t_start
    ret = np.concatenate(returns)
    finite = np.isfinite(ret)
    stats = {
        "task": args.task,
        "policy": args.policy,
        "episodes": int(ret.size),
        "horizon": task.spec.horizon,
        "return_mean": float(ret[finite].mean()) if finite.any() else float("nan"),
        "return_std": float(ret[finite].std()) if finite.any() else float("nan"),
        "return_min": float(ret[finite].min()) if finite.any() else float("nan"),
        "return_max": float(ret[finite].max()) if finite.any() else float("nan"),
        "nonfinite_count": int((~finite).sum()),
        "length_mean": float(np.concatenate(lengths).mean()),
        "terminated_rate": float(np.concatenate(terminated).mean()),
        "wall_s": wall,
        "first_call_s": compile_s,
        # steps the episodes took (Σ lengths; the engine stops stepping a batch whose episodes all
        # ended), and the episode × horizon slots of the batches run
        "steps_per_s": float(np.concatenate(lengths).sum()) / wall,
        "step_slots_per_s": n_chunks * chunk * task.spec.horizon / wall,
    }
    if args.json:
        print(_dump(stats))
    else:
        from rich.table import Table

        table = Table(title=f"{args.task}: {ret.size} episodes, policy {args.policy}")
        table.add_column("statistic")
        table.add_column("value", justify="right")
        for k, v in stats.items():
            table.add_row(k, f"{v:.6g}" if isinstance(v, float) else str(v))
        _console().print(table)
    return 0


# ---------------------------------------------------------------------------------------
# train


def _flat(prefix: str, value: Any) -> list[tuple[str, Any]]:
    if isinstance(value, dict) and value:
        return [item for k, v in value.items() for item in _flat(f"{prefix}.{k}" if prefix else k, v)]
    return [(prefix, value)]


def cmd_train(args: argparse.Namespace) -> int:
    from mpjax.search import METHODS
    from tasks.experiments import train as tr

    if args.list:
        print("representations × tasks: " + tr.combinations())
        print("methods: " + ", ".join(METHODS.names()))
        return 0
    file_values = tr.load_file(args.config) if args.config is not None else {}
    overrides = _parse_overrides(args.set)
    for flag, key in (
        ("task", "task"),
        ("representation", "representation"),
        ("method", "method"),
        ("trials", "trials"),
        ("generations", "generations"),
        ("seed", "seed"),
    ):
        if getattr(args, flag) is not None:
            overrides[key] = getattr(args, flag)
    if args.run_dir is not None:
        overrides["output.run_dir"] = str(_output_folder("--run-dir", args.run_dir))
    if args.no_progress:
        overrides["output.progress"] = False
    config = tr.resolve(file_values, overrides)
    run_dir = config.run_dir()
    checkpoints = run_dir / "checkpoints"
    has_run = checkpoints.is_dir() and any(p.name.isdigit() for p in checkpoints.iterdir())
    if args.eval_only and not has_run:
        raise CliError(f"--eval-only: no checkpoint in {run_dir}; train there first (or give its --run-dir)")
    if not (args.resume or args.eval_only) and has_run:
        raise CliError(
            f"{run_dir} holds a run's checkpoints: pass --resume to continue it, --eval-only to "
            "evaluate it, or another --run-dir"
        )
    _output_folder("--run-dir", run_dir)
    console = _console()
    mode = "evaluating" if args.eval_only else "resuming" if args.resume and has_run else "training"
    console.print(
        f"[bold]mpjax train[/]: {mode} {config.representation} on {config.task} with {config.method}, "
        f"{config.trials} trials × {config.iterations * config.chunk} generations; resolved config:",
        highlight=False,
    )
    for key, value in _flat("", tr.to_dict(config)):
        console.print(f"  {key} = {json.dumps(value)}", highlight=False, markup=False)
    compiled, result = tr.run(config, resume=args.resume, eval_only=args.eval_only)
    ev = result.eval_metrics or {}
    from rich.table import Table

    table = Table(
        title=f"{compiled.problem.name}: {config.method} after {result.iteration * config.chunk} "
        f"generations, cost over {config.output.eval_episodes} episodes (lower is better)"
    )
    for col in ("trial", "best sample", "search centre"):
        table.add_column(col, justify="right")
    best, center = ev.get("best_cost", []), ev.get("center_cost", [])
    for i, (b, c) in enumerate(zip(best, center, strict=True)):
        table.add_row(str(i), f"{b:.6g}", f"{c:.6g}")
    console.print(table)
    lines = [f"  eval:     {run_dir / 'eval.json'}", f"  config:   {run_dir / 'config.json'}"]
    if not args.eval_only:
        lines = [f"  metrics:  {run_dir / 'metrics.jsonl'}", f"  curve:    {run_dir / 'learning_curve.png'}", *lines]
        if config.output.tensorboard:
            lines.append(f"  tensorboard --logdir {run_dir / 'tensorboard'}")
    console.print(f"outputs in {run_dir}/:", highlight=False)
    for line in lines:
        console.print(line, soft_wrap=True, highlight=False, markup=False)
    return 0


# ---------------------------------------------------------------------------------------
# reproduce


def cmd_reproduce(args: argparse.Namespace) -> int:
    from mpjax.host import report as rep
    from tasks.experiments import ExperimentArgs, load_all, runs_under

    experiments = load_all()
    if args.list or not args.name:
        _list_reproductions(experiments, args.out)
        if args.list:
            return 0
        raise CliError("give an experiment NAME or --list; the experiments are listed above")
    if args.out is None:
        args.out = str(DEFAULT_RUNS / "reproduce")
    exp = experiments.get(args.name)
    if args.trials is not None:
        _check_int("--trials", args.trials, 1)
    _check_int("--seed", args.seed, 0, MAX_SEED)
    if args.backend not in exp.backends:
        raise CliError(
            f"--backend: experiment {args.name!r} runs on {', '.join(exp.backends)}, not {args.backend!r}; "
            "on mjx: " + ", ".join(n for n, e in experiments.items() if "mjx" in e.backends)
        )
    if args.partial and not exp.partial:
        able = ", ".join(n for n, e in experiments.items() if e.partial)
        raise CliError(f"--partial: experiment {args.name!r} cannot report partially; those that can: {able}")
    out = _output_folder("--out", args.out)
    from mpjax.host.bench import commit

    rev = commit()  # the code that runs: HEAD may move while a long reproduction runs
    t0 = time.perf_counter()
    from mpjax.host.runloop import RunLock

    # one process per --out (a second one gets RunDirLocked: exit 2); the run checkpoints go under it too.
    # --partial learns nothing and reads snapshots of the checkpoints: it may run beside the learners
    lock = contextlib.nullcontext() if args.partial else RunLock(out)
    with lock, runs_under(out):
        result = exp.run(
            ExperimentArgs(
                quick=args.quick, trials=args.trials, seed=args.seed, partial=args.partial, backend=args.backend
            )
        )
    folder, markdown = rep.write(result, out, time.perf_counter() - t0, rev=rev)
    print(markdown)
    print(f"written to {folder}/")
    return 0


def _list_reproductions(experiments: Any, out: str | None) -> None:
    """Every experiment with the standing of its last run: mode, commit, device, wall time, claims.

    The runs are read from ``--out`` when given, else from the committed ``results/reproduce`` (when
    this is a checkout), else from the default ``runs/reproduce``. Plain aligned lines (grep-able)."""
    from mpjax.host import report as rep

    if out is None:
        out = next((str(d) for d in (COMMITTED_REPRODUCTIONS, DEFAULT_RUNS / "reproduce") if d.is_dir()), None)
    # by folder: a part run alone lies in "lawer/tau", registered as "lawer-tau"
    standing = {res["_folder"].replace("/", "-"): rep.status(res) for res in rep.read_all(out)} if out else {}
    print(f"last runs read from: {out or 'none found'}")
    w = max(map(len, experiments), default=10)
    print(f"{'experiment':{w}s} {'mode':13s} {'commit':8s} {'device':22s} {'wall':>7s} {'claims':>6s}  description")
    for name, exp in experiments.items():
        st = standing.get(name)
        if st:
            wall = f"{st['wall_s']:.0f} s"
            score = f"{st['passed']:>3d}/{st['claims']:<2d}"
            head = f"{st['mode']:13s} {st['commit']:8s} {st['device'][:22]:22s} {wall:>7s} {score}"
        else:
            head = f"{'not run':13s} {'':8s} {'':22s} {'':>7s} {'':>6s}"
        print(f"{name:{w}s} {head}  {exp.description} [{exp.source}]")


# ---------------------------------------------------------------------------------------
# bench


def cmd_bench(args: argparse.Namespace) -> int:
    import benchmarks  # noqa: F401  (registers the benchmarks)
    from mpjax.host import bench

    if args.list:
        for name, b in bench.BENCHMARKS.items():
            print(f"{name:16s} {b.description}")
        return 0
    if args.write_md:  # checked before a benchmark runs
        _check_results_dir(args.results_dir)
        md = _output_file("--md", args.md)
    if args.name is not None:
        bench.BENCHMARKS.get(args.name)  # an unknown name: before the other checks
        sizes = _parse_sizes(args.sizes)
        folder = target = None
        if args.json is not None:
            if args.json.endswith(("/", os.sep)) or Path(args.json).is_dir():  # a folder: NAME-DEVICE.json inside it
                folder = _output_folder("--json", args.json)
            else:
                target = _output_file("--json", args.json)

        def json_path(result: dict) -> Path | None:  # where the complete result goes
            if folder is None:
                return target
            return folder / f"{result['benchmark']}-{bench.device_slug(result['device'])}.json"

        def partial_path(result: dict) -> Path:
            # a run stopped at a time limit still writes its finished rows, beside (never over) a
            # complete result: NAME-DEVICE.partial.json
            path = json_path(result)
            assert path is not None
            return path.with_name(path.stem + ".partial.json")

        written = folder is not None or target is not None
        result = bench.run_benchmark(
            args.name, quick=args.quick, sizes=sizes, partial_path=partial_path if written else None
        )
        target = json_path(result)
        if target is not None:
            path = bench.write_json(result, target)
            print(f"wrote {path}", file=sys.stderr)
        print(
            f"{result['benchmark']} on {result['device']['kind']} (jax {result['versions']['jax']}, "
            f"commit {result['commit']})"
        )
        print(bench.markdown_table(result))
    elif not args.write_md:
        raise CliError(
            "bench: give a benchmark NAME, --list or --write-md; valid benchmarks: "
            + ", ".join(bench.BENCHMARKS.names())
        )
    if args.write_md:
        try:
            path = bench.write_markdown(args.results_dir, md)
        except (ValueError, KeyError, TypeError, AttributeError) as err:  # a JSON file that is no benchmark result
            raise CliError(
                f"--results-dir={args.results_dir!r}: holds a file that is not a benchmark result ({err!r})"
            ) from None
        print(f"regenerated {path}", file=sys.stderr)
    return 0


def _parse_sizes(text: str | None) -> tuple[int, ...] | None:
    if text is None:
        return None
    try:
        sizes = tuple(int(s) for s in text.split(","))
    except ValueError:
        sizes = ()
    if not sizes or min(sizes) < 1:
        raise CliError(f"--sizes={text!r}: allowed are comma-separated integers ≥ 1 (e.g. 64,1024)")
    return sizes


def _check_results_dir(path: str) -> None:
    if not path.strip() or not Path(path).is_dir():
        raise CliError(f"--results-dir={path!r}: no such folder; allowed: a folder of benchmark JSON results")


# ---------------------------------------------------------------------------------------
# demo


DEMO_REPRODUCTIONS = ("pmp-via-point", "balance-push")
DEMO_QUICK = {"episodes": 8, "mjx_episodes": 4, "trials": 2}


def _demo_table(rows: list[dict], title: str):
    """The rollout study as a rich table that fits 80 columns (the terminal's default width)."""
    from rich import box
    from rich.table import Table

    from mpjax.host.study import CONSOLE_COLUMNS, table_cells

    table = Table(
        title=title, box=box.SIMPLE_HEAD, show_edge=False, pad_edge=False, collapse_padding=True, title_justify="left"
    )
    for col in CONSOLE_COLUMNS:
        table.add_column(col, justify="left" if col in ("task", "policy") else "right", no_wrap=True)
    for cells in table_cells(rows, CONSOLE_COLUMNS):
        table.add_row(*cells)
    return table


def _claims_table(name: str, claims: list[dict], wall_s: float, quick: bool):
    from rich import box
    from rich.table import Table

    from mpjax.host.study import format_sig

    n_pass = sum(c["pass"] for c in claims)
    mode = " (quick)" if quick else ""
    table = Table(
        title=f"{name}{mode}: {n_pass}/{len(claims)} claims pass, {wall_s:.0f} s",
        min_width=60,
        box=box.SIMPLE_HEAD,
        show_edge=False,
        pad_edge=False,
        collapse_padding=True,
        title_justify="left",
    )
    for col in ("claim", "paper", "ours", "pass"):
        table.add_column(col, justify="left" if col == "claim" else "right", overflow="fold")
    for c in claims:
        fmt = lambda v: format_sig(v) if isinstance(v, float) else str(v)  # noqa: E731
        table.add_row(c["id"], fmt(c["paper"]), fmt(c["ours"]), "yes" if c["pass"] else "MISS")
    return table


def _claims_markdown(name: str, folder: Path, claims: list[dict]) -> str:
    from mpjax.host.study import format_sig

    fmt = lambda v: format_sig(v) if isinstance(v, float) else str(v)  # noqa: E731
    lines = [
        f"### {name}: {sum(c['pass'] for c in claims)}/{len(claims)} claims pass ([report]({folder.name}/report.md))",
        "",
        "| claim | description | paper | ours | band | pass |",
        "|---|---|---|---|---|---|",
    ]
    lines += [
        f"| {c['id']} | {c['description']} | {fmt(c['paper'])} | {fmt(c['ours'])} | {c['band']} | "
        f"{'yes' if c['pass'] else 'MISS'} |"
        for c in claims
    ]
    return "\n".join(lines)


def cmd_demo(args: argparse.Namespace) -> int:
    from mpjax.host import report as rep
    from mpjax.host.study import markdown_table, plot_study, rollout_study
    from tasks import registry
    from tasks.experiments import ExperimentArgs, load_all, runs_under

    if args.episodes is not None:
        _check_int("--episodes", args.episodes, 1)
    episodes = args.episodes if args.episodes is not None else DEMO_QUICK["episodes"] if args.quick else 1024
    mjx_episodes = DEMO_QUICK["mjx_episodes"] if args.quick else min(episodes, 64)
    trials = DEMO_QUICK["trials"] if args.quick else None
    _check_int("--n-plot", args.n_plot, 1)
    _check_int("--seed", args.seed, 0, MAX_SEED)
    out = _output_folder("--out", args.out)
    built = {n: registry.make(n) for n in registry.names()}
    mjx_names = [n for n, task in built.items() if task.spec.backend == "mjx"]
    # Each MJX program takes 9-30 s to compile on a 2-core CPU: by default the demo shows one
    # twin beside its analytic task; --all-mjx shows all of them.
    shown_mjx = mjx_names if args.all_mjx else mjx_names[:1]
    console = _console()
    console.print(
        f"[bold]mpjax demo[/]{' --quick' if args.quick else ''}: every registered task rolled out in one "
        f"compiled call per task ({episodes} episodes; {mjx_episodes} for MJX), then the quick "
        + " and ".join(DEMO_REPRODUCTIONS)
        + " reproductions."
    )
    t0 = time.perf_counter()
    rows, panels = rollout_study(
        {n: t for n, t in built.items() if n not in mjx_names}, episodes=episodes, seed=args.seed, n_plot=args.n_plot
    )
    mjx_rows, mjx_panels = rollout_study(
        {n: built[n] for n in shown_mjx}, episodes=mjx_episodes, seed=args.seed, n_plot=args.n_plot
    )
    rows += mjx_rows
    panels.update(mjx_panels)
    skipped = [n for n in mjx_names if n not in shown_mjx]
    console.print(_demo_table(rows, "rollout study (returns: higher is better)"))
    if skipped:
        console.print(f"not shown (MJX compiles are slow; run with --all-mjx): {', '.join(skipped)}")
    figure = plot_study(panels, out / "rollout_study.png")
    (out / "rollout_study.json").write_text(_dump(rows) + "\n")
    summary = [
        "# mpjax demo" + (" (quick)" if args.quick else ""),
        "",
        f"Rollout study: {episodes} episodes per analytic task and policy, {mjx_episodes} per MJX twin; "
        "one compilation per task (the zero policy is the random one on the box [0, 0]). "
        "`compile s` is that task's one compilation; `Msteps/s` counts recorded steps per second of run time.",
        "",
        markdown_table(rows),
        "",
        "![rollout study](rollout_study.png)",
        "",
        "## Reproductions",
    ]
    reports = []
    experiments = load_all()
    for name in DEMO_REPRODUCTIONS:
        t1 = time.perf_counter()
        with runs_under(out):  # the run checkpoints too: nothing outside --out
            result = experiments.get(name).run(ExperimentArgs(quick=True, trials=trials, seed=args.seed))
        wall = time.perf_counter() - t1
        folder, _ = rep.write(result, out, wall)
        claims = [c.to_json() for c in result.claims]
        console.print(_claims_table(name, claims, wall, quick=True))
        summary += ["", _claims_markdown(name, folder, claims)]
        reports.append(folder / "report.md")
    summary_path = out / "summary.md"
    summary_path.write_text("\n".join(summary) + "\n")
    # the last lines: where everything is (one path per line, so nothing wraps at 80 columns)
    lines = [f"[bold]done[/] in {time.perf_counter() - t0:.0f} s; outputs in {out}/", f"  summary: {summary_path}"]
    lines += [f"  report:  {r}" for r in reports]
    lines.append(f"  figure:  {figure}")
    for r in reports:
        pngs = sorted(r.parent.glob("*.png"))
        if pngs:
            lines.append(f"  figures: {r.parent}/*.png ({', '.join(p.stem for p in pngs)})")
    for i, line in enumerate(lines):
        console.print(line, soft_wrap=True, highlight=False, markup=i == 0)  # paths are not markup
    return 0


# ---------------------------------------------------------------------------------------
# render


def _parse_camera(text: str | None, lookat: tuple[float, float, float] | None = None) -> Any:
    """``--camera``: ``AZIMUTH,ELEVATION,DISTANCE[,X,Y,Z]`` (degrees, m) or a camera's name;
    without X,Y,Z it looks at ``lookat`` (default: the grasp scene's)."""
    if text is None:
        return None
    from mpjax.host import render

    parts = text.split(",")
    try:
        values = [float(v) for v in parts]
    except ValueError:
        if len(parts) == 1:
            return text  # a named camera of the model
        raise CliError(f"--camera {text!r}: expected AZIMUTH,ELEVATION,DISTANCE[,X,Y,Z] or a camera name") from None
    if len(values) not in (3, 6) or not all(math.isfinite(v) for v in values) or values[2] <= 0:
        raise CliError(f"--camera {text!r}: expected AZIMUTH,ELEVATION,DISTANCE[,X,Y,Z], finite, with DISTANCE > 0")
    if len(values) == 6:
        lookat = (values[3], values[4], values[5])
    elif lookat is None:
        from tasks import grasp_render

        lookat = grasp_render.GRASP_CAMERA.lookat
    return render.Camera(lookat=lookat, distance=values[2], azimuth=values[0], elevation=values[1])


def _print_written(summary: dict) -> int:
    """The backend (and why it replaced a video, if it did), the frame count and the files."""
    note = f" ({summary['note']})" if summary.get("note") else ""
    print(f"backend: {summary['backend']}{note}; {summary['frames']} frames")
    for path in summary["paths"]:
        print(f"wrote {path}")
    return 0


GRASP_ONLY = {"object": "box", "grasp": 0, "n_clutter": None, "key": 0, "counterfactual": False, "pair": False}


def cmd_render(args: argparse.Namespace) -> int:
    if args.task == "grasp":
        return _render_grasp(args)
    used = [f"--{k.replace('_', '-')}" for k in GRASP_ONLY if getattr(args, k) not in (None, False)]
    if used:
        raise CliError(f"{', '.join(used)}: only for `mpjax render grasp`, not for task {args.task!r}")
    return _render_task(args)


def _render_task(args: argparse.Namespace) -> int:
    from mpjax import policies
    from tasks import registry, task_render

    if args.task not in registry.names():
        raise CliError(f"unknown task {args.task!r}; valid: grasp, {', '.join(registry.names())}")
    _check_int("--seed", args.seed, 0, MAX_SEED)
    if args.episodes is not None:
        _check_int("--episodes", args.episodes, 1, 10_000)
    if args.trial is not None:
        _check_int("--trial", args.trial, 0)
    overrides = _parse_overrides(args.set)
    policy = "zero" if args.policy is None else args.policy
    # the task (a run directory's, or checked against it) before any rollout
    from tasks.experiments import train_runs

    task_name, source = train_runs.resolve_policy(policy, args.task, args.trial)
    run = None if isinstance(source, str) else source
    registry.entry(task_name)
    out = args.out
    if out is None:  # "" is refused below, not read as the default
        label = policy if run is None else Path(policy).name or "run"
        suffix = ".gif" if task_render.has_mjcf(task_name) else ".png"
        out = str(DEFAULT_RUNS / "render" / f"{task_name}-{label}-seed{args.seed}{suffix}")
    task_render.check_args(task_name, out, episodes=args.episodes, width=args.width, height=args.height, fps=args.fps)
    camera = _parse_camera(args.camera, lookat=(0.0, 0.0, 0.0))
    out = str(_output_file("--out", out))
    kind = "built-in" if policy in policies.BUILTIN else "checkpointed"
    print(f"rolling out {task_name} under the {kind} policy {policy} (compiling takes a few seconds)...")
    summary = task_render.render_task(
        out,
        task_name,
        policy=source,
        overrides=overrides,
        episodes=args.episodes,
        seed=args.seed,
        width=args.width,
        height=args.height,
        fps=args.fps,
        camera=camera,
    )
    returns = [r for r in summary["returns"] if math.isfinite(r)]
    mean = f"{sum(returns) / len(returns):.4g}" if returns else "none finite"
    print(f"  {summary['episodes']} episode(s), mean return {mean}, episode 0: {summary['length'][0]} steps")
    if "run" in summary:
        r = summary["run"]
        print(f"  θ: {r['source']} of trial {r['trial']} at iteration {r['iteration']}")
    return _print_written(summary)


def _render_grasp(args: argparse.Namespace) -> int:
    from tasks import grasp_render

    if args.policy is not None or args.episodes is not None or args.set or args.trial is not None:
        raise CliError(
            "--policy, --episodes, --set, --trial: not for `mpjax render grasp` (it runs the reactive controller)"
        )
    for k, v in GRASP_ONLY.items():
        if getattr(args, k) is None:
            setattr(args, k, v)
    mode = "counterfactual" if args.counterfactual else "pair" if args.pair else "reactive"
    out = args.out
    if out is None:  # "" is refused below, not read as the default
        out = str(DEFAULT_RUNS / "render" / f"{args.object}-{args.grasp}-seed{args.seed}-{mode}.gif")
    # before the minute of compiling
    grasp_render.check_args(args.object, args.grasp, mode, out, width=args.width, height=args.height, fps=args.fps)
    _check_int("--seed", args.seed, 0, MAX_SEED)
    _check_int("--key", args.key, 0, MAX_SEED)
    from tasks import grasp_scene

    grasp_scene.scene_xml(args.object, seed=args.seed, n_clutter=args.n_clutter)  # checks --n-clutter (cheap)
    camera = _parse_camera(args.camera)
    out = str(_output_file("--out", out))
    print(f"running the {mode} attempt(s) of {args.object} grasp {args.grasp} (compiling takes about a minute)...")
    summary = grasp_render.render_grasp(
        out,
        args.object,
        args.grasp,
        seed=args.seed,
        n_clutter=args.n_clutter,
        mode=mode,
        key=args.key,
        width=args.width,
        height=args.height,
        fps=args.fps,
        camera=camera,
    )
    for a in summary["attempts"]:
        verdict = "success" if a["success"] else "no success"
        print(f"  {a['mode']}: reward {a['reward']:.3f}, {verdict}, rise {100 * a['rise']:.1f} cm")
    return _print_written(summary)


# ---------------------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="mpjax", description="Batched movement-skill learning in JAX.")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("tasks", help="list registered tasks, or every constant of one")
    p.add_argument("name", nargs="?", help="a task: show all its constants")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override before showing")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=cmd_tasks)

    p = sub.add_parser("rollout", help="roll out a built-in policy on a task and report returns")
    p.add_argument("task")
    p.add_argument("--episodes", type=int, default=1024)
    p.add_argument("--policy", default="random", help="zero or random")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--batch-size", type=int, default=65536, help="episodes per compiled call")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="task config/parameter override")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_rollout)

    p = sub.add_parser("train", help="train a task with a movement representation and a search method")
    p.add_argument("--config", default=None, metavar="FILE", help="a JSON or TOML config (see --set keys)")
    p.add_argument("--list", action="store_true", help="list the representation × task combinations and methods")
    p.add_argument("--task", default=None, help="a registered task (mpjax tasks)")
    p.add_argument("--representation", default=None, help="linear, dmp, pmp or templates")
    p.add_argument("--method", default=None, help="a search method (cmaes, pi2, ...)")
    p.add_argument("--trials", type=int, default=None, help="independent searches in one call")
    p.add_argument("--generations", type=int, default=None, help="generations per trial")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="config override (dotted: dmp.centers=time)")
    p.add_argument("--run-dir", default=None, help="run directory (default runs/train/TASK-REPRESENTATION-METHOD)")
    which = p.add_mutually_exclusive_group()
    which.add_argument("--resume", action="store_true", help="continue the run in --run-dir from its last checkpoint")
    which.add_argument("--eval-only", action="store_true", help="roll out the run's best policies; save eval.json")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("reproduce", help="reproduce a seed experiment and compare with its numbers")
    p.add_argument("name", nargs="?")
    p.add_argument("--list", action="store_true")
    p.add_argument("--quick", action="store_true")
    p.add_argument("--trials", type=int, default=None)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=None, help="output folder (default runs/reproduce)")
    p.add_argument(
        "--partial",
        action="store_true",
        help="learn nothing: report the learners finished so far from the checkpoints under --out (marked partial)",
    )
    p.add_argument(
        "--backend",
        default="analytic",
        choices=("analytic", "mjx"),
        help="the tasks' physics: analytic (default) or mjx (their MuJoCo MJX twins, where the experiment has them)",
    )
    p.set_defaults(func=cmd_reproduce)

    p = sub.add_parser("bench", help="run a registered benchmark")
    p.add_argument("name", nargs="?")
    p.add_argument("--list", action="store_true")
    p.add_argument("--quick", action="store_true", help="small sizes (a smoke test, not a measurement)")
    p.add_argument("--sizes", default=None, help="comma-separated batch sizes instead of the benchmark's defaults")
    p.add_argument(
        "--json", default=None, metavar="FILE", help="write the JSON result here (a folder: NAME-DEVICE.json)"
    )
    p.add_argument("--write-md", action="store_true", help="regenerate BENCHMARKS.md from results/bench")
    p.add_argument("--results-dir", default="results/bench")
    p.add_argument("--md", default="BENCHMARKS.md")
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser("demo", help="the main job: rollout study over the tasks + two quick reproductions")
    p.add_argument("--out", default=str(DEFAULT_RUNS / "demo"))
    p.add_argument("--episodes", type=int, default=None, help="episodes per task and policy (default 1024)")
    p.add_argument("--n-plot", type=int, default=8, help="episodes drawn per trajectory panel")
    p.add_argument("--all-mjx", action="store_true", help="show every MJX twin (default: the first one)")
    p.add_argument(
        "--quick",
        action="store_true",
        help=f"smoke run: {DEMO_QUICK['episodes']} episodes per task, {DEMO_QUICK['trials']} trials per reproduction",
    )
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser(
        "render",
        help="a video, an interactive HTML view or a stick-figure/torque PNG of a rollout (or a grasp attempt)",
    )
    p.add_argument("task", help="a registered task (mpjax tasks), or grasp (the MJX grasp task's attempts)")
    p.add_argument(
        "--policy",
        default=None,
        help="zero, random, or a run directory of mpjax train (its checkpointed θ; default zero)",
    )
    p.add_argument("--episodes", type=int, default=None, help="episodes rolled out (default 1; a PNG 10)")
    p.add_argument("--trial", type=int, default=None, help="which trial of a run (default: the lowest best cost)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="task config/parameter override")
    p.add_argument("--seed", type=int, default=0, help="seed of the episodes (grasp: of the scene's clutter)")
    g = p.add_argument_group("grasp only")
    g.add_argument("--object", default=None, help="box, can or paddle (default box)")
    g.add_argument("--grasp", type=int, default=None, help="index of the object's designed grasp (default 0)")
    g.add_argument("--n-clutter", type=int, default=None, help="clutter items (3..6, 0: none; default: from the seed)")
    g.add_argument("--key", type=int, default=None, help="seed of the attempt's placement and perception noise")
    which = g.add_mutually_exclusive_group()
    which.add_argument("--counterfactual", action="store_true", help="the attempt with the reactive parts off")
    which.add_argument("--pair", action="store_true", help="the reactive attempt and its counterfactual side by side")
    p.add_argument(
        "--out",
        default=None,
        help="PATH.gif, .mp4 (needs ffmpeg), .html (tasks with an MJCF) or .png (any task; default runs/render/...)",
    )
    p.add_argument("--width", type=int, default=320)
    p.add_argument("--height", type=int, default=240)
    p.add_argument("--fps", type=float, default=15.0, help="frames per second (control steps are subsampled)")
    p.add_argument(
        "--camera",
        default=None,
        help="AZIMUTH,ELEVATION,DISTANCE[,X,Y,Z] (degrees, m; default: fitted; grasp 270,-30,0.68,0,0,0.14)",
    )
    p.set_defaults(func=cmd_render)
    return parser


EIGEN_FLAG = "--xla_cpu_multi_thread_eigen=false"


def single_threaded_eigen() -> bool:
    """Add ``--xla_cpu_multi_thread_eigen=false`` to ``XLA_FLAGS`` (before JAX starts its backend)
    unless ``XLA_FLAGS`` already sets that flag; returns whether it was added.

    Why: long reproductions on the CPU (many compiled programs in one process; vmapped VIP
    updates with linear-algebra calls inside while-loops) deadlocked in XLA's multi-threaded
    Eigen pool: ``vip --quick`` stopped at 0 % CPU in the 4-link part's second program call,
    twice, while the same part ran through in a fresh process; with a single-threaded Eigen pool
    (PyAutoFit's fix for a like hang, their issues #1528/#1530) the combined run completed. The
    cause is not known: ``mpjax bench vip`` still stopped at its first whole-trial call with the
    flag set. One cause the flag does not cure was found (2026-12-25, gdb on a 2-core CPU,
    jaxlib 0.10.2): a batched LAPACK triangular solve (``vmap(jacfwd)`` through ``mjx.step``)
    fans out into the intra-op pool from inside it, and every pool thread then waits in
    ``lapack_strsm_ffi`` (:meth:`mpjax.sim.MirrorTask.linearize` avoids it on a CPU). Only the
    CPU backend reads the flag; ``XLA_FLAGS=--xla_cpu_multi_thread_eigen=true`` opts out."""
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_cpu_multi_thread_eigen" in flags:
        return False
    os.environ["XLA_FLAGS"] = f"{flags} {EIGEN_FLAG}".strip()
    return True


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.command == "reproduce":
        single_threaded_eigen()  # before the first computation starts the backend
    try:
        return args.func(args)
    except (CliError, ValueError) as err:
        print(f"mpjax {args.command}: error: {err}", file=sys.stderr)
        return 2
    except RuntimeError as err:  # a run folder in use, a full disk: one line, not a traceback
        from mpjax.host.runloop import CheckpointWriteError, RunDirLocked

        if not isinstance(err, (RunDirLocked, CheckpointWriteError)):
            raise
        print(f"mpjax {args.command}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
