"""Kill-and-resume and same-seed determinism of every quick reproduction; writes
``results/reliability/kill_resume.json`` (issue 26, items 2 and 5).

    python scripts/kill_resume.py                       # every reproduction, 10 kills each
    python scripts/kill_resume.py --targets cgb-bandit,pmp-via-point --kills 12 --jobs 2
    python scripts/kill_resume.py --continue            # skip targets already in the report

Per target (``mpjax reproduce NAME --quick``, the top-level reproductions of ``reproduce --list``
by default, not their parts): two uninterrupted runs (their results must be bit-identical:
item 5), then >= ``--kills`` SIGKILLs at random points and during checkpoint writes, each followed
by a restart in the same ``--out`` that resumes, and the completed result compared with the
first uninterrupted one (bit-identical on the CPU). The harness is ``tests/reliability/kill_resume.py``.
Targets run side by side (``--jobs``); the report is rewritten after each target.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("JAX_PLATFORMS", "cpu")

from mpjax.host import jsonio  # noqa: E402
from mpjax.host.bench import commit, versions  # noqa: E402
from tests.reliability import kill_resume as kr  # noqa: E402


def reproductions() -> list[str]:
    """The top-level reproductions (``reproduce --list`` without the "... only" parts)."""
    listing = subprocess.run(
        [sys.executable, "-m", "mpjax.cli", "reproduce", "--list"],
        env=kr.environment(),
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    return [line.split()[0] for line in listing.splitlines() if line.strip() and " only" not in line]


def one_target(name: str, kills: int, seed: int, workdir: Path) -> dict:
    target = kr.Target.reproduction(name)
    t0 = time.perf_counter()
    first = kr.run_clean(target, workdir / "clean1")
    second = kr.run_clean(target, workdir / "clean2")
    record: dict = {"clean_wall_s": round(first["wall_s"], 2), "checkpoints": first["checkpoints"]}
    if first["rc"] != 0 or first["result"] is None:
        record |= {"error": f"uninterrupted run failed (exit {first['rc']})", "stderr": first["stderr"]}
        return record
    diff = kr.differences(kr.canonical(first["result"]), kr.canonical(second["result"] or {}))
    record["deterministic"] = second["rc"] == 0 and not diff
    record["determinism_differences"] = diff
    campaigns = kr.kill_campaigns(
        target, workdir / "kills", first["result"], first["wall_s"], kills, seed=seed, checkpoints=first["checkpoints"]
    )
    record |= campaigns
    record["wall_s"] = round(time.perf_counter() - t0, 1)
    return record


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--targets", default=None, help="comma-separated reproductions (default: all top-level)")
    parser.add_argument("--kills", type=int, default=10, help="SIGKILLs per target (at least)")
    parser.add_argument("--jobs", type=int, default=1, help="targets run side by side")
    parser.add_argument("--seed", type=int, default=0, help="seed of the kill times")
    parser.add_argument("--continue", dest="cont", action="store_true", help="keep the report's finished targets")
    parser.add_argument("--out", default=str(ROOT / "results" / "reliability" / "kill_resume.json"))
    parser.add_argument("--workdir", default=None, help="where the runs go (default: a temporary folder)")
    args = parser.parse_args(argv)
    if args.kills < 1 or args.jobs < 1:
        parser.error(f"--kills={args.kills} and --jobs={args.jobs} must be >= 1")
    names = args.targets.split(",") if args.targets else reproductions()
    out = Path(args.out)
    import json

    report = json.loads(out.read_text()) if args.cont and out.exists() else {"targets": {}}
    done = {n for n, r in report["targets"].items() if "error" not in r}
    todo = [n for n in names if n not in done]
    report |= {
        "what": "kill-and-resume (issue 26 item 2) and same-seed determinism (item 5) of the quick reproductions",
        "command": "python scripts/kill_resume.py " + " ".join(argv if argv is not None else sys.argv[1:]),
        "kills_per_target": args.kills,
        "commit": commit(),
        "versions": versions(),
        "host_cpus": os.cpu_count(),
    }
    work = Path(args.workdir) if args.workdir else Path(tempfile.mkdtemp(prefix="mpjax-kill-"))

    def write() -> None:
        targets = report["targets"]
        report["totals"] = {
            "targets": len(targets),
            "kills": sum(r.get("kills", 0) for r in targets.values()),
            "kills_during_write": sum(r.get("kills_during_write", 0) for r in targets.values()),
            "resumed_identical": sum(bool(r.get("all_identical")) for r in targets.values()),
            "deterministic": sum(bool(r.get("deterministic")) for r in targets.values()),
        }
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(jsonio.dumps(report, indent=2) + "\n")

    with concurrent.futures.ThreadPoolExecutor(args.jobs) as pool:
        futures = {pool.submit(one_target, n, args.kills, args.seed + i, work / n): n for i, n in enumerate(todo)}
        for future in concurrent.futures.as_completed(futures):
            name = futures[future]
            try:
                report["targets"][name] = future.result()
            except Exception as err:  # the harness itself broke on this target: record it, go on
                report["targets"][name] = {"error": f"{type(err).__name__}: {err}"}
            r = report["targets"][name]
            print(
                f"{name:16s} kills {r.get('kills', 0):3d} (write {r.get('kills_during_write', 0)})  "
                f"identical {r.get('all_identical')}  deterministic {r.get('deterministic')}  {r.get('wall_s')} s",
                file=sys.stderr,
                flush=True,
            )
            write()
    write()
    t = report["totals"]
    print(f"{t['kills']} kills over {t['targets']} targets; wrote {out}", file=sys.stderr)
    ok = all(r.get("all_identical") and r.get("deterministic") for r in report["targets"].values())
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
