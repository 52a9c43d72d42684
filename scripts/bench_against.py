"""Run CPU benchmarks side by side in two checkouts (e.g. before and after a refactor).

    python scripts/bench_against.py OTHER_TREE NAME[:SIZES] ... [--rounds 2] [--out FILE]

Each benchmark (``mpjax bench NAME --sizes SIZES --json``) runs alternately in OTHER_TREE and
in this checkout, ``--rounds`` times each (other, this, other, this, ...), with this checkout's
interpreter, so that both trees meet the same machine state. Per benchmark row it prints the
median run time ``ours_s`` of each tree over the rounds and their ratio (this / other): a
ratio within a few per cent of 1 is "within noise" for a code path that should not have
changed. A tree whose ``mpjax.cli bench`` lacks NAME fails with its own message.

The other tree must be importable as ``mpjax`` from its root (a git worktree of an older
commit: ``git worktree add /tmp/base REV``); its ``tasks`` and ``benchmarks`` packages are the
ones imported there.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]


def _run(tree: Path, name: str, sizes: str | None) -> list[dict]:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "result.json"
        argv = [sys.executable, "-m", "mpjax.cli", "bench", name, "--json", str(out)]
        if sizes:
            argv += ["--sizes", sizes]
        env = {**os.environ, "JAX_PLATFORMS": "cpu", "PYTHONPATH": str(tree)}
        proc = subprocess.run(argv, cwd=tree, env=env, capture_output=True, text=True)
        if proc.returncode != 0:
            raise SystemExit(f"{name} in {tree} failed:\n{proc.stdout[-2000:]}\n{proc.stderr[-4000:]}")
        return json.loads(out.read_text())["rows"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("other", type=Path, help="the other checkout (e.g. a worktree of the old commit)")
    parser.add_argument("benchmarks", nargs="+", help="NAME or NAME:SIZES (comma-separated sizes)")
    parser.add_argument("--rounds", type=int, default=2, help="runs per tree, alternating (default 2)")
    parser.add_argument("--out", type=Path, default=None, help="write the comparison as JSON here")
    args = parser.parse_args()
    if args.rounds < 1:
        raise SystemExit(f"--rounds={args.rounds} must be ≥ 1")
    if not (args.other / "mpjax" / "cli.py").exists():
        raise SystemExit(f"other={str(args.other)!r} is not an mpjax checkout (no mpjax/cli.py)")
    report = []
    for spec in args.benchmarks:
        name, _, sizes = spec.partition(":")
        times: dict[str, dict[str, list[float]]] = {"other": {}, "this": {}}
        for _ in range(args.rounds):
            for label, tree in (("other", args.other), ("this", HERE)):
                for row in _run(tree, name, sizes or None):
                    times[label].setdefault(row["case"], []).append(row["ours_s"])
        for case in times["this"]:
            if case not in times["other"]:
                print(f"{name:16s} {case[:48]:48s}  only in this tree")
                continue
            other, this = statistics.median(times["other"][case]), statistics.median(times["this"][case])
            report.append({"benchmark": name, "case": case, "other_s": other, "this_s": this, "ratio": this / other})
            print(f"{name:16s} {case[:48]:48s}  other {other:.4g} s  this {this:.4g} s  ratio {this / other:.3f}")
    if args.out:
        args.out.write_text(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
