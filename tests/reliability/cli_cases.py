"""Hostile command lines for every ``mpjax`` subcommand, and the check each must pass.

Shared by ``tests/reliability/test_fuzz_cli.py`` (few examples, part of ``make test``) and
``scripts/fuzz.py`` (many, ``results/reliability/fuzz.json``).

A case is an argv plus what the fuzzer knows about it: which arguments it made hostile for sure
(an unknown name, a count below one, a non-finite ``--set``, an output folder that cannot be
made), and where the command may write. :func:`check` runs ``mpjax.cli.main(argv)`` in-process in
a fresh working folder and asserts the contract of the CLI (issue 26):

* the exit status is 0 or 2, and never another exception;
* status 2 comes with exactly one line on stderr, ``mpjax ...: error: ...``, naming one of the
  hostile arguments (when the case has one, it must be 2);
* nothing appears in the working folder outside the places the case may write (``--out``).

What would start long work — the reproductions, benchmarks, the grasp render, the demo's rollout
study — is replaced by stubs while the fuzzer runs (:func:`stubbed_work`): the stubs stand at the
point where the command has accepted its arguments, and write a file where the real work would
(the run checkpoint of a reproduction under :func:`tasks.experiments.runs_root`), so that where
the outputs land is checked too. Rollouts and task listings run for real at tiny sizes.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import os
import string
from collections.abc import Iterator
from pathlib import Path

from hypothesis import strategies as st

from mpjax import cli

# a few analytic tasks for rollouts that run (each distinct config compiles once, ~0.5 s); the
# script's "full" level uses every analytic task
ROLLOUT_TASKS = ("pendulum-swingup", "cannon")
PREPARED = ("afile", "results-bad")  # made in every working folder (see :func:`workdir`)

# text an attacker could type: printable, no NUL (an argv cannot hold one)
TEXT = st.text(alphabet=string.ascii_letters + string.digits + string.punctuation + " äé…", max_size=12)
NONFINITE = st.sampled_from(["nan", "NaN", "-nan", "inf", "-inf", "Infinity", "-Infinity", "1e400", "-1e400"])
NOT_INT = st.sampled_from(["", " ", "x", "1.5", "1e3", "nan", "inf", "0x10", "--", "1,2", "½"])


@dataclasses.dataclass(frozen=True)
class Case:
    """argv, the hostile arguments (each with the names an error may give it), where writes may go."""

    argv: tuple[str, ...]
    bad: tuple[tuple[str, ...], ...] = ()
    writes: tuple[str, ...] = ()  # paths relative to the working folder; "" = nowhere


class WouldWork(Exception):
    """A stub was reached: the command accepted its arguments and would start long work."""


# ---------------------------------------------------------------------------------------
# argument pieces: (tokens, hostile names or None)


def _arg(flag: str, valid: st.SearchStrategy, bad: st.SearchStrategy, names: tuple[str, ...] | None = None):
    """``flag VALUE`` with a valid value (not hostile) or a hostile one (named by ``names``)."""
    names = names or (flag,)
    return st.one_of(
        valid.map(lambda v: ((flag, str(v)), None)),
        bad.map(lambda v: ((f"{flag}={v}",), names)),  # --flag=VALUE: a VALUE like -1 is no option
    )


def _counts(flag: str, valid: st.SearchStrategy, minimum: int = 1):
    bad_ints = st.integers(-(10**30), minimum - 1).map(str)
    return _arg(flag, valid, st.one_of(bad_ints, NOT_INT))


def _seed(flag: str = "--seed"):
    big = st.integers(2**32, 10**30).map(str)
    return _arg(flag, st.integers(0, 2**32 - 1), st.one_of(st.integers(-(10**20), -1).map(str), big, NOT_INT))


def _path_value(good: str):
    """A folder path: a writable one under the working folder (maybe through ``..``), or one that
    cannot be a folder (an empty string, below an existing file, in /proc)."""
    valid = st.sampled_from([good, f"{good}/deeper", f"sub/../{good}", f"./{good}/"])
    bad = st.sampled_from(["", " ", "afile", "afile/below", "/proc/forbidden", "/proc/x/y/z", "/dev/null/x"])
    return valid, bad


def _out(flag: str = "--out", good: str = "out"):
    valid, bad = _path_value(good)
    return st.one_of(valid.map(lambda v: ((flag, v), None, v)), bad.map(lambda v: ((flag, v), (flag,), None)))


def _flags(*flags: str):
    return st.lists(st.sampled_from(flags), unique=True, max_size=len(flags)).map(tuple)


# ---------------------------------------------------------------------------------------
# --set pairs


MALFORMED_SET = st.sampled_from(["", "=", "=1", "c2", " =1", "=nan"])
PARAM_BAD = st.one_of(
    NONFINITE,
    st.sampled_from(["null", "abc", '""', "true", "[]", "[1, [2]]", "{}", '{"a": 1}', "[1, 2, 3, 4, 5, 6, 7]"]),
)
CONFIG_BAD = {
    "horizon": st.sampled_from(["0", "-1", "1.5", "nan", "true", "[]", "null", "x", "1e400"]),
    "dt": st.one_of(NONFINITE, st.sampled_from(["0", "-0.1", "x", "[0.1, 0.2]", "true", "null", "{}"])),
    "substeps": st.sampled_from(["0", "-3", "2.5", "true", "x", "nan"]),
    "integrator": st.one_of(TEXT.filter(lambda s: s not in ("euler", "semi_implicit_euler", "rk4")), st.just("[]")),
    "dtype": st.sampled_from(["float16", "int32", "", "x", "1", "float64"]),  # float64 needs x64: refused
}


# values for a task's own config fields (start, push_links, via_time, n_links, ...): some are fine
ODD_VALUES = st.one_of(
    PARAM_BAD, st.sampled_from(["-1", "0", "1", "2", "0.37", '"x"', '"random"', "[0]", "[9]", "[0.5]"])
)


def _odd_config(name: str):
    """``--set FIELD=VALUE`` for the task's own config fields, with values that may or may not be
    allowed (not counted as hostile: either answer is fine, but no traceback)."""
    from tasks import registry

    fields = tuple(sorted(set(registry.entry(name).default_config().__dataclass_fields__) - set(CONFIG_BAD)))
    if not fields:
        return st.just(())
    return st.lists(st.tuples(st.sampled_from(fields), ODD_VALUES).map(lambda kv: f"{kv[0]}={kv[1]}"), max_size=1).map(
        tuple
    )


def _set_pairs(params: tuple[str, ...]):
    """Hostile ``--set`` pairs: malformed, unknown keys, bad config values, bad parameter values."""
    unknown = TEXT.filter(lambda k: k and "=" not in k and k not in params and k not in CONFIG_BAD)
    pairs = st.one_of(
        MALFORMED_SET.map(lambda s: (s, ("--set", "KEY=VALUE"))),
        st.tuples(unknown, st.sampled_from(["1", "nan", "x"])).map(lambda kv: (f"{kv[0]}={kv[1]}", (kv[0], "--set"))),
        st.sampled_from(sorted(CONFIG_BAD)).flatmap(lambda k: CONFIG_BAD[k].map(lambda v: (f"{k}={v}", (k, "--set")))),
        *(
            [st.tuples(st.sampled_from(params), PARAM_BAD).map(lambda kv: (f"{kv[0]}={kv[1]}", (kv[0], "--set")))]
            if params
            else []
        ),
    )
    return pairs


def _valid_sets(params: tuple[str, ...]):
    """``--set`` pairs that are fine: finite parameter values (no recompilation: params are leaves)."""
    if not params:
        return st.just(())
    value = st.sampled_from(["0", "0.5", "1", "2.5", "1e3"])
    return st.lists(st.tuples(st.sampled_from(params), value).map(lambda kv: f"{kv[0]}={kv[1]}"), max_size=2).map(tuple)


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        yield


def _positional(argv: list[str], value: str) -> list[str]:
    """``argv`` with the positional ``value`` after the subcommand, or after ``--`` at the end
    when it looks like an option (``-x``)."""
    return [*argv, "--", value] if value.startswith("-") else [argv[0], value, *argv[1:]]


def _short_horizon(task_name: str) -> int:
    """The shortest of 2, 1 steps the task accepts (its default otherwise)."""
    from tasks import registry

    for horizon in (2, 1):
        try:
            registry.make(task_name, horizon=horizon)
            return horizon
        except ValueError:
            pass
    return registry.entry(task_name).default_config().horizon


def _scalar_params(task_name: str) -> tuple[str, ...]:
    """The task's parameters that are scalars (a scalar override of a vector broadcasts)."""
    from tasks import registry

    constants = registry.entry(task_name).constants()
    return tuple(k for k, v in constants["params"].items() if not isinstance(v, list))


# ---------------------------------------------------------------------------------------
# the subcommands


def _draw_overrides(draw, argv: list[str], bad: list[tuple[str, ...]], params, odd_config_of: str | None) -> None:
    """Append ``--set`` pairs to ``argv``: up to two hostile ones (each naming its parameter in
    ``bad``), then, if the case is still good, valid ones and odd config values of ``odd_config_of``."""
    for pair, names in draw(st.lists(_set_pairs(params), max_size=2)):
        argv += [f"--set={pair}"]
        bad.append(names)
    if not bad:
        argv += [f"--set={p}" for p in draw(_valid_sets(params))]
        if odd_config_of is not None:
            argv += [f"--set={p}" for p in draw(_odd_config(odd_config_of))]


def tasks_cases(analytic: tuple[str, ...]):
    @st.composite
    def build(draw):
        if draw(st.booleans()):
            return Case(("tasks", "--json"))
        name = draw(st.one_of(st.sampled_from(analytic), TEXT.filter(lambda s: s not in analytic)))
        bad: list[tuple[str, ...]] = [] if name in analytic else [("task", name)]
        argv = ["tasks", "--json"]
        params = _scalar_params(name) if name in analytic else ()
        _draw_overrides(draw, argv, bad, params, name)
        return Case(tuple(_positional(argv, name)), tuple(bad))

    return build()


def rollout_cases(tasks: tuple[str, ...], others: tuple[str, ...]):
    """Rollouts of 1–3 episodes over 2 steps on ``tasks`` (they run); other task names only with
    an argument that is refused before the task is built."""

    @st.composite
    def build(draw):
        bad: list[tuple[str, ...]] = []
        argv = ["rollout"]
        name = draw(st.one_of(st.sampled_from(tasks), st.sampled_from(others), TEXT.filter(lambda s: s not in others)))
        if name not in tasks and name not in others:
            bad.append(("task", name))
        for piece in (
            _counts("--episodes", st.integers(1, 3)),
            _counts("--batch-size", st.sampled_from([1, 2, 65536, 10**12])),
            _seed(),
            _arg(
                "--policy",
                st.sampled_from(["zero", "random"]),
                TEXT.filter(lambda s: s not in ("zero", "random")),
                ("--policy", "policy"),
            ),
        ):
            if draw(st.booleans()):
                tokens, names = draw(piece)
                argv += list(tokens)
                if names:
                    bad.append(names)
        refused_before_build = bool(bad)
        if name in tasks:
            argv += [f"--set=horizon={_short_horizon(name)}"]
        params = _scalar_params(name) if name in tasks else ()
        _draw_overrides(draw, argv, bad, params, name if name in tasks else None)
        if name in others and not refused_before_build:  # an MJX task (seconds to build): refuse first
            argv += ["--episodes=0"]
            bad.append(("--episodes",))
        return Case(tuple(_positional([*argv, "--json"], name)), tuple(bad))

    return build()


def reproduce_cases(names: tuple[str, ...]):
    @st.composite
    def build(draw):
        if draw(st.integers(0, 9)) == 0:
            return Case(("reproduce", "--list"))
        bad: list[tuple[str, ...]] = []
        argv = ["reproduce"]
        name = draw(st.one_of(st.sampled_from(names), TEXT.filter(lambda s: s not in names), st.none()))
        if name is None:
            bad.append(("NAME", "--list"))
        elif name not in names:
            bad.append(("experiment", name))
        argv += list(draw(_flags("--quick")))
        for piece in (_counts("--trials", st.integers(1, 10**6)), _seed()):
            if draw(st.booleans()):
                tokens, names_ = draw(piece)
                argv += list(tokens)
                if names_:
                    bad.append(names_)
        writes = "runs/reproduce"
        if draw(st.booleans()):
            tokens, names_, folder = draw(_out())
            argv += list(tokens)
            writes = folder or ""
            if names_:
                bad.append(names_)
        return Case(tuple(argv if name is None else _positional(argv, name)), tuple(bad), (writes,))

    return build()


def bench_cases(names: tuple[str, ...]):
    @st.composite
    def build(draw):
        kind = draw(st.integers(0, 3))
        if kind == 0:
            return Case(("bench", "--list"))
        bad: list[tuple[str, ...]] = []
        writes: list[str] = []
        argv = ["bench"]
        if kind == 1:  # --write-md: a results folder (fine, missing or holding bad JSON) and an md file
            argv += ["--write-md"]
            results = draw(st.sampled_from(["results", "missing", "results-bad", "", "afile"]))
            argv += [f"--results-dir={results}"]
            if results != "results":
                bad.append(("--results-dir",))
            md_valid, md_bad = (
                st.sampled_from(["md/B.md", "B.md", "sub/../B2.md"]),
                st.sampled_from(["", "afile/B.md", "/proc/forbidden/B.md", "md/"]),
            )
            md = draw(st.one_of(md_valid, md_bad))
            argv += [f"--md={md}"]
            if md in ("", "afile/B.md", "/proc/forbidden/B.md", "md/"):
                bad.append(("--md",))
            else:
                writes.append(md)
            return Case(tuple(argv), tuple(bad), tuple(writes) or ("",))
        name = draw(st.one_of(st.sampled_from(names), TEXT.filter(lambda s: s not in names)))
        if name not in names:
            bad.append(("benchmark", name))
        argv += list(draw(_flags("--quick")))
        if draw(st.booleans()):
            sizes = draw(
                st.one_of(
                    st.lists(st.integers(1, 10**6), min_size=1, max_size=3).map(lambda v: ",".join(map(str, v))),
                    st.sampled_from(["", "0", "-4", "a,b", "1,,2", "1.5", "nan", "64,-1"]),
                )
            )
            argv += [f"--sizes={sizes}"]
            if not sizes or any(not s.isdigit() or int(s) < 1 for s in sizes.split(",")):
                bad.append(("--sizes",))
        if draw(st.booleans()):
            target = draw(
                st.sampled_from(["res/x.json", "res/", "x.json", "", "afile/x.json", "/proc/forbidden/x.json"])
            )
            argv += [f"--json={target}"]
            if target in ("", "afile/x.json", "/proc/forbidden/x.json"):
                bad.append(("--json",))
            else:
                writes.append(target)
        return Case(tuple(_positional(argv, name)), tuple(bad), tuple(writes) or ("",))

    return build()


def demo_cases():
    """Only command lines with a refused argument (the demo itself takes minutes)."""

    @st.composite
    def build(draw):
        bad: list[tuple[str, ...]] = []
        argv = ["demo", *draw(_flags("--quick", "--all-mjx"))]
        for piece in (_counts("--episodes", st.integers(1, 4)), _counts("--n-plot", st.integers(1, 4)), _seed()):
            if draw(st.booleans()):
                tokens, names = draw(piece)
                argv += list(tokens)
                if names:
                    bad.append(names)
        tokens, names, folder = draw(_out())
        argv += list(tokens)
        if names:
            bad.append(names)
        if not bad:
            argv += ["--n-plot=0"]
            bad.append(("--n-plot",))
        return Case(tuple(argv), tuple(bad), (folder or "",))

    return build()


def render_cases():
    @st.composite
    def build(draw):
        bad: list[tuple[str, ...]] = []
        what = draw(st.one_of(st.just("grasp"), TEXT.filter(lambda s: s != "grasp")))
        argv = ["render"]
        if what != "grasp":
            bad.append(("what", "grasp"))
        obj = draw(
            st.one_of(
                st.sampled_from(["box", "can", "paddle"]), TEXT.filter(lambda s: s not in ("box", "can", "paddle"))
            )
        )
        argv += [f"--object={obj}"]
        if obj not in ("box", "can", "paddle"):
            bad.append(("object",))
        pieces = (
            _arg("--grasp", st.just(0), st.sampled_from(["-1", "99", "x", "1.5"]), ("--grasp", "index", "grasp")),
            _seed(),
            _seed("--key"),
            _arg(
                "--n-clutter",
                st.sampled_from([0, 3, 6]),
                st.sampled_from(["1", "7", "-1", "x"]),
                ("n_clutter", "--n-clutter"),
            ),
            _arg(
                "--width",
                st.sampled_from([16, 320]),
                st.sampled_from(["0", "15", "1921", "-5", "x"]),
                ("width", "--width"),
            ),
            _arg("--height", st.sampled_from([16, 240]), st.sampled_from(["0", "2000", "x"]), ("height", "--height")),
            _arg(
                "--fps",
                st.sampled_from([0.5, 15.0]),
                st.one_of(NONFINITE, st.sampled_from(["0", "101", "-1", "x"])),
                ("fps", "--fps"),
            ),
            _arg(
                "--camera",
                st.sampled_from(["270,-30,0.68", "0,0,1,0,0,0"]),
                st.sampled_from(["1,2", "1,2,0", "1,2,-1", "nan,0,1", "0,0,inf", "1,2,3,4", ",", "a,b,c"]),
                ("--camera",),
            ),
        )
        for piece in pieces:
            if draw(st.booleans()):
                tokens, names = draw(piece)
                argv += list(tokens)
                if names:
                    bad.append(names)
        argv += list(draw(st.sampled_from([(), ("--counterfactual",), ("--pair",), ("--pair", "--counterfactual")])))
        if "--pair" in argv and "--counterfactual" in argv:
            bad.append(("--pair", "--counterfactual"))
        writes = "runs/render"
        if draw(st.booleans()):
            out = draw(
                st.sampled_from(
                    ["v/a.gif", "a.html", "sub/../b.gif", "a.txt", "", "afile/a.gif", "/proc/forbidden/a.gif", "v/"]
                )
            )
            argv += [f"--out={out}"]
            if out in ("a.txt", "", "afile/a.gif", "/proc/forbidden/a.gif", "v/"):
                bad.append(("--out", "out"))
                writes = ""
            else:
                writes = out
        return Case(tuple(_positional(argv, what)), tuple(bad), (writes,))

    return build()


def argparse_cases():
    """Command lines argparse itself refuses: unknown subcommands and options, missing values."""
    sub = st.sampled_from(["tasks", "rollout", "reproduce", "bench", "demo", "render"])
    return st.one_of(
        TEXT.filter(
            lambda s: s not in ("tasks", "rollout", "reproduce", "bench", "demo", "render") and not s.startswith("-")
        ).map(lambda s: Case((s,), (("command", "choose from"),))),
        st.just(Case((), (("command", "required"),))),
        st.tuples(sub, st.sampled_from(["--nope", "--episodes", "--out", "--seed", "--set"])).map(
            lambda a: Case(a, ((a[1], "argument", "unrecognized"),))
        ),
    )


# ---------------------------------------------------------------------------------------
# running one case


@contextlib.contextmanager
def workdir(root: Path) -> Iterator[Path]:
    """A fresh working folder ``root/cwd`` (``..`` stays inside ``root``), with an existing file
    ``afile`` and a results folder ``results-bad`` holding JSON that is no benchmark result."""
    cwd = root / "cwd"
    cwd.mkdir(parents=True)
    (cwd / "afile").write_text("a file, not a folder\n")
    (cwd / "results").mkdir()
    (cwd / "results-bad").mkdir()
    (cwd / "results-bad" / "broken.json").write_text("{not json")
    (cwd / "results-bad" / "other.json").write_text('{"benchmark": 1}')
    before = os.getcwd()
    os.chdir(cwd)
    try:
        yield cwd
    finally:
        os.chdir(before)


def _files(root: Path) -> set[Path]:
    return {p for p in root.rglob("*")}


def check(case: Case, root: Path) -> None:
    """Run ``case`` in a fresh working folder under ``root`` and assert the CLI contract."""
    root.mkdir(parents=True, exist_ok=True)
    with workdir(root) as cwd:
        before = _files(root)
        out, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = cli.main(list(case.argv))
            except SystemExit as stop:  # argparse
                code = stop.code if isinstance(stop.code, int) else 2
            except WouldWork as stub:
                code = 0 if not case.bad else f"started work ({stub}) although {case.bad} are hostile"
        stderr = err.getvalue()
        assert code in (0, 2), f"{case.argv}: exit {code!r}; stderr {stderr!r}"
        if case.bad:
            assert code == 2, f"{case.argv}: accepted hostile {case.bad} (exit 0)"
        if code == 2:
            lines = stderr.strip().splitlines()
            assert len(lines) == 1, f"{case.argv}: stderr is not one line: {stderr!r}"
            assert lines[0].startswith("mpjax") and "error:" in lines[0], f"{case.argv}: {lines[0]!r}"
            if case.bad:
                text = lines[0].lower()
                named = [n.lower() for names in case.bad for n in names]
                named += [repr(n)[1:-1] for n in named]  # as a message's {value!r} shows it
                assert any(n in text for n in named), (
                    f"{case.argv}: {lines[0]!r} names none of the hostile arguments {case.bad}"
                )
        allowed = [(cwd / w).resolve() for w in case.writes if w]
        for path in sorted(_files(root) - before):
            resolved = path.resolve()
            # inside an allowed path, or a folder made to hold one
            ok = any(
                resolved == a or a in resolved.parents or (resolved in a.parents and path.is_dir()) for a in allowed
            )
            assert ok, f"{case.argv}: wrote {path.relative_to(root)} outside {case.writes} (exit {code})"
        if code == 0 and case.argv[:1] == ("reproduce",) and "--list" not in case.argv:
            # the stub experiment's run checkpoint sits under --out (issue 26: not under ./runs)
            assert any(p.name == "checkpoint.json" for p in _files(root) - before), f"{case.argv}: no checkpoint"


# ---------------------------------------------------------------------------------------
# stubs for the long work


def _fake_report(name: str):
    def run(args):
        from mpjax.host.report import Report
        from tasks.experiments import RunsPath

        run_dir = RunsPath(name) / "stub"  # where a real experiment keeps its checkpoints
        run_dir.mkdir(parents=True, exist_ok=True)
        (run_dir / "checkpoint.json").write_text("{}\n")
        return Report(experiment=name, quick=args.quick, claims=[])

    return run


def _fake_benchmark(name: str, quick: bool = False, sizes=None, partial_path=None) -> dict:
    from mpjax.host import bench

    bench.BENCHMARKS.get(name)
    return {
        "benchmark": name,
        "device": bench.device(),
        "versions": bench.versions(),
        "commit": "stub",
        "quick": quick,
        "rows": [],
    }


def _fake_render(out, *args, **kwargs) -> dict:
    Path(out).write_text("stub\n")
    return {"attempts": [], "backend": "stub", "frames": 0, "paths": [str(out)]}


def _fake_study(*args, **kwargs):
    raise WouldWork("demo rollout study")


@contextlib.contextmanager
def stubbed_work() -> Iterator[dict]:
    """Replace the long work behind the CLI by stubs (module docstring); yields the registries' names."""
    import benchmarks  # noqa: F401  (registers the benchmarks)
    from mpjax.host import bench, study
    from tasks import grasp_render, registry
    from tasks.experiments import EXPERIMENTS, Experiment, load_all

    load_all()
    saved_exps = dict(EXPERIMENTS._entries)
    saved = (bench.run_benchmark, grasp_render.render_grasp, study.rollout_study)
    try:
        for name, exp in saved_exps.items():
            EXPERIMENTS._entries[name] = Experiment(name, exp.description, _fake_report(name), exp.source)
        bench.run_benchmark, grasp_render.render_grasp, study.rollout_study = _fake_benchmark, _fake_render, _fake_study
        names = registry.names()
        analytic = tuple(n for n in names if registry.entry(n).__class__.__name__ == "TaskEntry")
        yield {
            "experiments": tuple(saved_exps),
            "benchmarks": tuple(bench.BENCHMARKS.names()),
            "tasks": tuple(names),
            "analytic": analytic,
        }
    finally:
        EXPERIMENTS._entries.clear()
        EXPERIMENTS._entries.update(saved_exps)
        bench.run_benchmark, grasp_render.render_grasp, study.rollout_study = saved


def full_rollout_tasks(names: dict) -> tuple[str, ...]:
    """Every analytic task (the script's rollouts; the tests use :data:`ROLLOUT_TASKS`)."""
    return names["analytic"]


def targets(names: dict, rollout_tasks: tuple[str, ...] = ROLLOUT_TASKS) -> dict[str, st.SearchStrategy]:
    """Strategy per fuzz target (one per subcommand, and argparse's own errors)."""
    others = tuple(n for n in names["tasks"] if n not in rollout_tasks)
    return {
        "cli.argparse": argparse_cases(),
        "cli.tasks": tasks_cases(names["analytic"]),
        "cli.rollout": rollout_cases(rollout_tasks, others),
        "cli.reproduce": reproduce_cases(names["experiments"]),
        "cli.bench": bench_cases(names["benchmarks"]),
        "cli.demo": demo_cases(),
        "cli.render": render_cases(),
    }
