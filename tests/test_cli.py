import json
import subprocess
import sys
from pathlib import Path

import pytest

from mpjax import cli
from tasks import registry

ROOT = Path(__file__).resolve().parents[1]


def run_cli(capsys, *argv):
    code = cli.main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_installed_command_lists_tasks_as_json():
    exe = Path(sys.executable).with_name("mpjax")
    proc = subprocess.run([str(exe), "tasks", "--json"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    rows = json.loads(proc.stdout)
    assert [r["name"] for r in rows] == registry.names()
    pend = rows[0]
    assert (pend["state_dim"], pend["action_dim"], pend["dt"], pend["horizon"], pend["backend"]) == (
        2,
        1,
        0.05,
        150,
        "analytic",
    )


def test_tasks_table(capsys):
    code, out, _ = run_cli(capsys, "tasks")
    assert code == 0 and "balance-4link" in out and "cannon" in out


def test_task_constants(capsys):
    code, out, _ = run_cli(capsys, "tasks", "balance-4link", "--json", "--set", "control_noise_std=5")
    assert code == 0
    constants = json.loads(out)
    assert constants["config"]["dt"] == 0.01 and constants["config"]["horizon"] == 500
    assert constants["params"]["chain.torque_limit"] == [70.0, 500.0, 500.0, 250.0]
    assert constants["params"]["control_noise_std"] == 5.0


def test_rollout_json_statistics(capsys):
    code, out, _ = run_cli(
        capsys, "rollout", "via-point", "--episodes", "6", "--policy", "zero", "--json", "--set", "control_noise_std=0"
    )
    assert code == 0
    stats = json.loads(out)
    assert stats["episodes"] == 6 and stats["nonfinite_count"] == 0
    # zero control, no noise: C = 10⁴·10·1² + 10⁵·0.2² exactly
    assert stats["return_mean"] == pytest.approx(-104000.0) and stats["return_std"] == pytest.approx(0.0, abs=1e-6)


def test_rollout_chunks_with_same_statistics_shape(capsys):
    code, out, _ = run_cli(
        capsys, "rollout", "pendulum-swingup", "--episodes", "10", "--batch-size", "4", "--set", "horizon=5", "--json"
    )
    assert code == 0 and json.loads(out)["episodes"] == 10


@pytest.mark.parametrize(
    "argv, message",
    [
        (["rollout", "nope"], "unknown task 'nope'; valid tasks: pendulum-swingup"),
        (["rollout", "cannon", "--policy", "clever"], "unknown policy 'clever'; valid policies: zero, random"),
        (["reproduce", "nothing"], "unknown experiment 'nothing'; valid experiments: "),
        (["bench", "nothing"], "unknown benchmark 'nothing'; valid benchmarks: "),
        (["rollout", "cannon", "--set", "wind"], "expected KEY=VALUE"),
    ],
)
def test_unknown_names_exit_nonzero_listing_valid_ones(capsys, argv, message):
    code, _, err = run_cli(capsys, *argv)
    assert code == 2 and message in err


def test_reproduce_writes_the_report_of_a_registered_experiment(capsys, tmp_path, monkeypatch):
    """The ``reproduce`` command path; the real reproductions' contracts are checked on the
    outputs of the demo (tests/test_demo.py) and of their own smoke tests."""
    from mpjax.host.claims import ClaimSpec, Within, evaluate
    from mpjax.host.report import Report
    from tasks.experiments import EXPERIMENTS, Experiment, load_all

    load_all()
    seen = []
    claims = [ClaimSpec("c1", "one claim", 1.0, Within(rel=0.1), ours="x")]

    def run(args):
        seen.append(args)
        return Report(experiment="tiny", quick=args.quick, claims=evaluate(claims, {"x": 1.05}))

    monkeypatch.setitem(EXPERIMENTS._entries, "tiny", Experiment("tiny", "a test experiment", run, "nowhere"))
    code, out, _ = run_cli(
        capsys, "reproduce", "tiny", "--quick", "--trials", "2", "--seed", "3", "--out", str(tmp_path)
    )
    assert code == 0 and "1/1 claims pass" in out and f"written to {tmp_path / 'tiny'}/" in out
    assert seen[0].quick and seen[0].trials == 2 and seen[0].seed == 3
    results = json.loads((tmp_path / "tiny" / "results.json").read_text())
    assert results["experiment"] == "tiny" and results["claims"][0]["pass"] is True
    assert (tmp_path / "tiny" / "report.md").exists() and (tmp_path / "README.md").exists()
    index = (tmp_path / "README.md").read_text()
    assert "| [tiny](tiny/report.md) | quick |" in index and "| 1/1 | 0 | 0/0 |" in index
    # --list: every experiment with the standing of its last run in --out
    code, out, _ = run_cli(capsys, "reproduce", "--list", "--out", str(tmp_path))
    line = next(t for t in out.splitlines() if t.startswith("tiny "))
    assert code == 0 and "quick" in line and "cpu" in line and "1/1" in line
    assert any(t.split()[:3] == ["pmp-via-point", "not", "run"] for t in out.splitlines())
    # --partial only where the experiment can report partially (it names those that can)
    code, _, err = run_cli(capsys, "reproduce", "tiny", "--partial", "--out", str(tmp_path))
    assert code == 2 and "--partial: experiment 'tiny' cannot report partially" in err and "lawer-pendulum" in err
    partial = Experiment("tiny", "a test experiment", run, "nowhere", partial=True)
    monkeypatch.setitem(EXPERIMENTS._entries, "tiny", partial)
    code, out, _ = run_cli(capsys, "reproduce", "tiny", "--partial", "--out", str(tmp_path))
    assert code == 0 and seen[-1].partial and not seen[0].partial


def test_bench_contract_and_markdown(capsys, tmp_path):
    out_json = tmp_path / "bench" / "rollout-cpu.json"
    code, _, _ = run_cli(capsys, "bench", "rollout", "--quick", "--json", str(out_json))
    assert code == 0
    result = json.loads(out_json.read_text())
    assert {"benchmark", "device", "versions", "commit", "rows"} <= set(result)
    assert result["device"]["platform"] == "cpu" and result["versions"]["jax"]
    cases = {r["case"] for r in result["rows"]}
    assert {"pendulum-swingup B=1", "acrobot-swingup B=64", "balance-4link B=64"} <= cases
    for r in result["rows"]:
        assert {"case", "ours_s", "compile_s", "peer", "peer_s", "ratio"} <= set(r)
        assert r["ours_s"] > 0 and len(r["ours_runs_s"]) >= 5
        if r["peer"]:
            assert r["ratio"] == pytest.approx(r["peer_s"] / r["ours_s"])
    assert any(r["peer"] and "gymnasium" in r["peer"] for r in result["rows"])
    md = tmp_path / "BENCHMARKS.md"
    code, _, _ = run_cli(capsys, "bench", "--write-md", "--results-dir", str(out_json.parent), "--md", str(md))
    assert code == 0 and "| pendulum-swingup B=1 |" in md.read_text()


def test_reproduce_runs_single_threaded_eigen_unless_told(monkeypatch):
    monkeypatch.setenv("XLA_FLAGS", "--xla_backend_optimization_level=0")
    assert cli.single_threaded_eigen()
    assert (
        cli.EIGEN_FLAG in cli.os.environ["XLA_FLAGS"].split() and "optimization_level=0" in cli.os.environ["XLA_FLAGS"]
    )
    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=true")
    assert not cli.single_threaded_eigen()  # the user's own setting wins
    assert cli.os.environ["XLA_FLAGS"] == "--xla_cpu_multi_thread_eigen=true"


def test_bench_stopped_run_writes_its_finished_rows(monkeypatch, tmp_path):
    """A benchmark stopped mid-run (here an exception; on a GPU a time limit's SIGTERM) keeps its rows."""
    from mpjax.host import bench

    def run(quick, sizes):
        bench.row("first", bench.Timing(0.1, (1.0,) * 5))
        raise RuntimeError("out of time")

    monkeypatch.setitem(bench.BENCHMARKS._entries, "stops", bench.Benchmark("stops", "a stopped run", run))
    target = tmp_path / "stops.json"
    with pytest.raises(RuntimeError, match="out of time"):
        bench.run_benchmark("stops", partial_path=target)
    result = json.loads(target.read_text())
    assert result["partial"] is True and [r["case"] for r in result["rows"]] == ["first"]
    assert bench._LIVE_ROWS is None  # collection ends with the run
    assert "**partial**" in bench.write_markdown(tmp_path, tmp_path / "B.md").read_text()


def test_full_studies_section_sums_each_learners_processes(tmp_path):
    """BENCHMARKS.md's FULL STUDIES rows: per learner, its wall segments summed per device; quick runs left out."""
    from mpjax.host import bench

    segments = [{"device": "H100", "wall_s": 100.0}, {"device": "H100", "wall_s": 50.5}]
    segments.append({"device": "cpu", "wall_s": 1.0})
    data = {"fig": {"PMP": {"wall_segments": segments}}}
    full = {"experiment": "study", "quick": False, "commit": "abc", "data": data}
    for name, result in (("study", full), ("quick", full | {"experiment": "q", "quick": True})):
        (tmp_path / "reproduce" / name).mkdir(parents=True)
        (tmp_path / "reproduce" / name / "results.json").write_text(json.dumps(result))
    lines = bench.studies_markdown(tmp_path / "reproduce")
    assert lines[1] == "# Full studies"
    assert lines[-1] == "| study | fig/PMP | `abc` | H100: 150 s in 2 process(es); cpu: 1 s in 1 process(es) | 152 |"
    assert not any("| q |" in line for line in lines)
    assert bench.studies_markdown(tmp_path / "nothing") == []
    from mpjax.host import report

    full = full | {"claims": [], "device": {"kind": "cpu"}}
    assert report.status(full)["device"] == "cpu (learned on H100)"  # the reproductions index


def test_backends_section_compares_walls_and_verdicts(tmp_path):
    """scripts/reproduce_backends.py's comparison and BENCHMARKS.md's BOTH BACKENDS rows: walls,
    their ratio, the claims passed on each and the verdicts that differ."""
    import importlib.util

    from mpjax.host import bench

    path = Path(__file__).resolve().parents[1] / "scripts" / "reproduce_backends.py"
    spec = importlib.util.spec_from_file_location("reproduce_backends", path)
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    dev = {"kind": "cpu", "host_cpus": 2}

    def row(backend, wall, verdicts):
        return {"experiment": "vip-balance2", "backend": backend, "quick": True, "process_wall_s": wall,
                "passed": sum(verdicts.values()), "claims": len(verdicts), "verdicts": verdicts,
                "device": dev, "commit": "abcdef123456789"}  # fmt: skip

    rows = [row("analytic", 100.0, {"a": True, "b": False}), row("mjx", 250.0, {"a": True, "b": True})]
    rows.append({"experiment": "mt-balance2", "backend": "mjx", "quick": True, "error": "boom", "rc": None,
                 "process_wall_s": 3600.0})  # fmt: skip
    (c, failed) = script.compare(rows)
    assert c["mjx_over_analytic"] == 2.5 and c["verdicts_differ"] == ["b"] and c["mjx_passed"] == "2/2"
    assert failed["error"] == {"mjx": "boom"}
    result = {"rows": rows, "comparison": [c, failed], "notes": ["episodes agree"]}
    (tmp_path / "backends-cpu.json").write_text(json.dumps(result))
    lines = bench.backends_markdown(tmp_path)
    assert lines[1] == "# Reproductions on both backends"
    assert "| vip-balance2 | quick | cpu (2 host threads), `abcdef123456` | 100 | 250 | 2.5 | 1/2 / 2/2 | b |" in lines
    stopped = [line for line in lines if line.startswith("| mt-balance2 | quick |")]
    assert len(stopped) == 1 and "| not run | stopped after 3600 s |" in stopped[0]
    assert lines[-1] == "- `backends-cpu.json`: episodes agree"
    assert bench.backends_markdown(tmp_path / "nothing") == []
