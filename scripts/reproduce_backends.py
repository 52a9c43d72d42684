"""Run reproductions on both physics backends and compare: wall time and claim verdicts.

Issue 24 item 6: every reproduction whose tasks have MJX twins (``mpjax reproduce NAME --backend
mjx``) must pass the same claims on MJX as on the analytic models, and the wall times of the two
are reported. This script runs each named reproduction once per backend, each in a fresh
``mpjax reproduce`` process with fresh run folders (nothing resumes, compilation included: the
time a user waits), and writes one JSON with, per reproduction and backend, the wall time, the
part wall times, the claims passed and every claim's verdict, and whether the verdicts agree::

    python scripts/reproduce_backends.py --quick --out runs/backends \\
        --json results/reproduce/backends-cpu.json lawer-pendulum vip-balance2 mt-balance2

``BENCHMARKS.md`` renders every ``results/reproduce/backends-*.json`` (``mpjax bench --write-md``).
These are single runs of whole studies, not medians of timed calls: the ratio says where the time
goes, not a steady-state speed (``mjx-rollout`` in BENCHMARKS.md is that benchmark).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

BACKENDS = ("analytic", "mjx")
DEFAULT = ("lawer-pendulum", "vip-balance2", "mt-balance2", "pmp-balance4")


def _results(folder: Path) -> dict | None:
    found = sorted(folder.glob("**/results.json"))
    return json.loads(found[0].read_text()) if found else None


def run_one(name: str, backend: str, out: Path, quick: bool, seed: int, timeout_s: float) -> dict:
    """One ``mpjax reproduce`` process; its wall time and the report's claims (None on failure)."""
    folder = out / backend / name
    cmd = [sys.executable, "-m", "mpjax.cli", "reproduce", name, "--backend", backend, "--seed", str(seed)]
    cmd += ["--out", str(folder)] + (["--quick"] if quick else [])
    t0 = time.perf_counter()
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s)
        rc, tail = proc.returncode, (proc.stdout + proc.stderr)[-2000:]
    except subprocess.TimeoutExpired:
        rc, tail = None, f"stopped after {timeout_s:.0f} s"
    wall = time.perf_counter() - t0
    res = _results(folder) if rc == 0 else None
    row: dict = {"experiment": name, "backend": backend, "process_wall_s": wall, "rc": rc}
    if res is None:
        row["error"] = tail
        return row
    claims = res["claims"]
    row |= {
        "report_wall_s": res.get("wall_time_s"),
        "part_wall_s": {
            k: v["part_wall_s"] for k, v in res["data"].items() if "part_wall_s" in (v if isinstance(v, dict) else {})
        },
        "passed": sum(bool(c["pass"]) for c in claims),
        "claims": len(claims),
        "verdicts": {c["id"]: bool(c["pass"]) for c in claims},
        "ours": {c["id"]: c.get("ours") for c in claims},
        "commit": res.get("commit"),
        "device": res.get("device"),
        "versions": res.get("versions"),
    }
    return row


def compare(rows: list[dict]) -> list[dict]:
    """Per experiment and mode: both walls, the mjx / analytic ratio and the claims whose verdicts differ."""
    out = []
    for name, quick in dict.fromkeys((r["experiment"], r.get("quick")) for r in rows):
        by = {r["backend"]: r for r in rows if r["experiment"] == name and r.get("quick") == quick}
        a, m = by.get("analytic", {}), by.get("mjx", {})
        entry: dict = {"experiment": name, "quick": quick}
        if "verdicts" in a and "verdicts" in m:
            entry |= {
                "analytic_s": a["process_wall_s"],
                "mjx_s": m["process_wall_s"],
                "mjx_over_analytic": m["process_wall_s"] / a["process_wall_s"],
                "analytic_passed": f"{a['passed']}/{a['claims']}",
                "mjx_passed": f"{m['passed']}/{m['claims']}",
                "verdicts_differ": sorted(k for k in a["verdicts"] if a["verdicts"][k] != m["verdicts"].get(k)),
            }
        else:
            entry["error"] = {b: r.get("error") for b, r in by.items() if "error" in r}
            # what each side did: its wall and claims, or how it ended (rc None: stopped at --timeout)
            entry["sides"] = {
                b: f"{r['process_wall_s']:.0f} s, {r['passed']}/{r['claims']}"
                if "verdicts" in r
                else f"{'stopped after' if r.get('rc') is None else 'failed after'} {r['process_wall_s']:.0f} s"
                for b, r in by.items()
            }
        out.append(entry)
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("names", nargs="*", default=list(DEFAULT), help=f"reproductions (default {' '.join(DEFAULT)})")
    p.add_argument("--quick", action="store_true", help="their --quick modes")
    p.add_argument(
        "--backend",
        action="append",
        choices=BACKENDS,
        help="run only this backend (repeatable; default both): the other's rows already in --json are kept",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, help="a folder for the runs and reports (fresh: nothing resumes)")
    p.add_argument("--json", required=True, help="the comparison's JSON file (merged: rows of other names kept)")
    p.add_argument("--note", action="append", default=[], help="a finding to print under the table (repeatable)")
    p.add_argument("--timeout", type=float, default=3600.0, help="seconds per reproduction process (default 3600)")
    args = p.parse_args(argv)
    from tasks.experiments import load_all

    experiments = load_all()
    for n in args.names:
        if n not in experiments.names():
            p.error(f"experiment={n!r} is not known; see `mpjax reproduce --list`")
        if "mjx" not in experiments.get(n).backends:
            able = ", ".join(k for k, e in experiments.items() if "mjx" in e.backends)
            p.error(f"experiment={n!r} has no mjx backend; those that have: {able}")
    out, backends = Path(args.out), tuple(args.backend or BACKENDS)
    used = [f"{b}/{n}" for b in backends for n in args.names if (out / b / n).exists()]
    if used:
        p.error(f"--out={args.out!r} holds {', '.join(used)}: the runs must start fresh (nothing resumed)")
    target = Path(args.json)
    old = json.loads(target.read_text()) if target.exists() else {"rows": []}
    rows = [
        r
        for r in old["rows"]
        if r["experiment"] not in args.names or r.get("quick") != args.quick or r["backend"] not in backends
    ]
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    for name in args.names:
        for backend in backends:
            row = run_one(name, backend, out, args.quick, args.seed, args.timeout) | {"quick": args.quick}
            rows.append(row)
            done = f"{row['passed']}/{row['claims']} claims" if "passed" in row else f"failed (rc {row['rc']})"
            print(f"{name} on {backend}: {row['process_wall_s']:.0f} s, {done}", flush=True)
            target.parent.mkdir(parents=True, exist_ok=True)
            result = {
                "description": "whole reproductions on the analytic models and on their MJX twins (one fresh "
                "process each, compilation included)",
                "date": datetime.now(UTC).isoformat(timespec="seconds"),
                "rows": rows,
                "comparison": compare(rows),
                "notes": [*old.get("notes", []), *args.note],
            }
            target.write_text(json.dumps(result, indent=1, default=str) + "\n")
    for c in result["comparison"]:
        if "mjx_s" in c:
            print(
                f"{c['experiment']:16s} analytic {c['analytic_s']:7.0f} s {c['analytic_passed']:>6s}   mjx "
                f"{c['mjx_s']:7.0f} s {c['mjx_passed']:>6s}   ×{c['mjx_over_analytic']:.1f}   "
                f"verdicts differ: {', '.join(c['verdicts_differ']) or 'none'}"
            )
        else:
            print(f"{c['experiment']:16s} failed: {c['error']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
