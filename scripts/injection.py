"""Run the NaN/overflow injection suite and write ``results/reliability/injection.json``.

    python scripts/injection.py

The suite is ``tests/reliability/test_injection.py`` (issue 26, item 3; it also runs in ``make
test``): every search method, PMP generations, LAWER/FQI iterations, GP conditioning, LWR
queries, CGB decisions and VIP updates, each fed a random 5–20 % of NaN/±inf samples. Its tests
record, through pytest's ``record_property``, what they injected and what the learner counted
(``injection`` properties); this script runs them under pytest and collects those records with
each test's outcome into a report, which ``mpjax bench --write-md`` summarises in the
RELIABILITY section of BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import datetime
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("JAX_PLATFORMS", "cpu")

import pytest  # noqa: E402

from mpjax.host import jsonio  # noqa: E402
from mpjax.host.bench import commit, versions  # noqa: E402

SUITE = "tests/reliability/test_injection.py"


class Collector:
    """A pytest plugin that keeps each test's outcome and its ``injection`` records."""

    def __init__(self) -> None:
        self.tests: dict[str, dict] = {}

    def pytest_runtest_logreport(self, report) -> None:
        entry = self.tests.setdefault(report.nodeid, {"test": report.nodeid.split("::", 1)[1], "records": []})
        if report.when == "call" or report.outcome != "passed":
            entry["outcome"] = report.outcome
            entry["duration_s"] = round(report.duration, 2)
        if report.when == "call":  # each phase's report carries the test's properties so far
            entry["records"] = [value for name, value in report.user_properties if name == "injection"]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default=str(ROOT / "results" / "reliability" / "injection.json"))
    args = parser.parse_args(argv)
    collector = Collector()
    t0 = time.perf_counter()
    code = pytest.main([str(ROOT / SUITE), "-q", "-p", "no:cacheprovider", "-n", "0"], plugins=[collector])
    tests = list(collector.tests.values())
    records = [r for t in tests for r in t["records"]]
    report = {
        "what": "NaN/overflow injection (issue 26 item 3): what each learner was fed and what it counted",
        "command": " ".join(["python scripts/injection.py", *(argv if argv is not None else sys.argv[1:])]),
        "suite": SUITE,
        "commit": commit(),
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "versions": versions(),
        "wall_s": round(time.perf_counter() - t0, 1),
        "totals": {
            "tests": len(tests),
            "passed": sum(t.get("outcome") == "passed" for t in tests),
            "failed": sum(t.get("outcome") == "failed" for t in tests),
            "cases": len(records),
            "injected": sum(r["injected"] or 0 for r in records),
            "counted": sum(r["counted"] or 0 for r in records),
        },
        "tests": tests,
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(jsonio.dumps(report, indent=2) + "\n")
    print(f"wrote {out}: {report['totals']}", file=sys.stderr)
    return int(code)


if __name__ == "__main__":
    sys.exit(main())
