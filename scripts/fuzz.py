"""Fuzz the public surface of mpjax with many examples; write ``results/reliability/fuzz.json``.

    python scripts/fuzz.py                 # ~500 cases per target (a few minutes on a laptop CPU)
    python scripts/fuzz.py --examples 2000 # more
    python scripts/fuzz.py --quick         # a smoke run (tests/reliability/test_fuzz_script.py)
    python scripts/fuzz.py --only cli.rollout,api.gp --out /tmp/fuzz.json

The strategies and checks are those of ``tests/reliability/`` (``cli_cases.py``: every subcommand
of ``mpjax``; ``api_cases.py``: the constructors and entry points of the library); the tests run
a few dozen examples of each, this script many more, and records per target the cases tried and
failed, with the first failures' messages. A failure is a broken contract: an exit status other
than 0 or 2, an error that is not one line naming the argument, a write outside ``--out`` (the
CLI); an exception other than a ``ValueError`` naming the argument, or a non-finite result (the
API). The run continues past failures (hypothesis keeps exploring), so the counts are of distinct
generated cases, not of shrunk examples.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
import traceback
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # tests.reliability: the strategies are shared with the tests
os.environ.setdefault("JAX_PLATFORMS", "cpu")

import hypothesis  # noqa: E402
from hypothesis import HealthCheck, given, settings  # noqa: E402

from mpjax.host import jsonio  # noqa: E402
from mpjax.host.bench import commit, versions  # noqa: E402

FAILURES_KEPT = 5  # messages kept per target


def run_target(name: str, strategy, check, examples: int, seed: int) -> dict:
    """Run ``examples`` cases of ``strategy`` through ``check(case)``; count tried and failed."""
    tried, failed, first = 0, 0, []
    t0 = time.perf_counter()

    @settings(
        max_examples=examples,
        deadline=None,
        database=None,
        suppress_health_check=list(HealthCheck),
    )
    @given(strategy)
    def probe(case):
        nonlocal tried, failed
        tried += 1
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("error")  # as in the test suite: a silent overflow in a cast fails
                check(case)
        except Exception as err:  # a broken contract: counted, and the search goes on
            failed += 1
            if len(first) < FAILURES_KEPT:
                first.append({"case": repr(case)[:400], "error": f"{type(err).__name__}: {err}"[:600]})

    hypothesis.seed(seed)(probe)()
    return {"tried": tried, "failed": failed, "wall_s": round(time.perf_counter() - t0, 2), "failures": first}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--examples", type=int, default=500, help="cases per target")
    parser.add_argument("--quick", action="store_true", help="5 cases per target, rollouts on two tasks (a smoke run)")
    parser.add_argument("--only", default=None, help="comma-separated target names (default: all)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=str(ROOT / "results" / "reliability" / "fuzz.json"))
    args = parser.parse_args(argv)
    examples = 5 if args.quick else args.examples
    if examples < 1:
        parser.error(f"--examples={examples} must be ≥ 1")

    from tests.reliability import api_cases, cli_cases

    results: dict[str, dict] = {}
    t0 = time.perf_counter()
    with cli_cases.stubbed_work() as names, tempfile.TemporaryDirectory(prefix="mpjax-fuzz-") as tmp:
        rollout_tasks = cli_cases.ROLLOUT_TASKS if args.quick else cli_cases.full_rollout_tasks(names)
        cli_targets = cli_cases.targets(names, rollout_tasks=rollout_tasks)
        counter = iter(range(10**9))

        def cli_check(case):
            cli_cases.check(case, Path(tmp) / f"case{next(counter)}")

        targets = {name: (strategy, cli_check) for name, strategy in cli_targets.items()}
        targets.update({name: (strategy, api_cases.check) for name, strategy in api_cases.targets().items()})
        wanted = args.only.split(",") if args.only else list(targets)
        unknown = [w for w in wanted if w not in targets]
        if unknown:
            parser.error(f"--only: unknown target(s) {unknown}; valid: {', '.join(targets)}")
        for name in wanted:
            strategy, check = targets[name]
            try:
                results[name] = run_target(name, strategy, check, examples, args.seed)
            except Exception:  # the strategy itself broke: report it, run the others
                results[name] = {"tried": 0, "failed": 1, "failures": [{"error": traceback.format_exc()[-600:]}]}
            r = results[name]
            print(
                f"{name:24s} tried {r['tried']:6d}  failed {r['failed']:4d}  {r.get('wall_s', 0):7.1f} s",
                file=sys.stderr,
            )
    totals = {"tried": sum(r["tried"] for r in results.values()), "failed": sum(r["failed"] for r in results.values())}
    report = {
        "what": "fuzzing the public surface (issue 26, item 1): cases tried and failed per target",
        "command": "python scripts/fuzz.py " + " ".join(argv if argv is not None else sys.argv[1:]),
        "examples_per_target": examples,
        "seed": args.seed,
        "commit": commit(),
        "versions": versions(),
        "wall_s": round(time.perf_counter() - t0, 1),
        "totals": totals,
        "targets": results,
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(jsonio.dumps(report, indent=2) + "\n")
    print(f"{totals['tried']} cases, {totals['failed']} failed; wrote {out}", file=sys.stderr)
    return 1 if totals["failed"] else 0


if __name__ == "__main__":
    sys.exit(main())
