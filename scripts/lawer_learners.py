"""Learn selected learners of the ``lawer`` reproduction's pendulum part, so that they can run in
parallel processes (one per core) into separate run folders.

``mpjax reproduce lawer-pendulum --out DIR`` learns every method at every c₂ one after another in
one process; on a 2-core machine the four methods × two c₂ × 10 trials take most of a day, CE-LWR
the longest. This script learns a chosen subset, in the given order, checkpointed and resumable
exactly as the reproduction does (same run folders, same seeds, same configs): copy (or point)
the folders it fills into one ``--out`` and the reproduction finds every learner done and only
judges, plots and reports. ``--partial`` of the reproduction reports whatever has finished.
Several processes may share one ``--out``: a learner another process holds is skipped.

Usage::

    MPJAX_COMMIT=<sha> taskset -c 1 python scripts/lawer_learners.py --out runs/lawer-a \\
        LAWER@0.005 LAWER@0.025 CE-Tree@0.005 CE-Tree@0.025
"""

from __future__ import annotations

import argparse
import time

from mpjax.host import runloop
from tasks.experiments import lawer, runs_under


def parse_learner(text: str) -> tuple[str, float]:
    """``METHOD@C2`` -> (method, c2); ValueError naming what is allowed."""
    method, sep, c2 = text.partition("@")
    if not sep or method not in lawer.METHODS:
        raise ValueError(f"learner={text!r} must be METHOD@C2 with METHOD one of {', '.join(lawer.METHODS)}")
    if float(c2) not in lawer.C2S:
        raise ValueError(f"learner={text!r}: c2 must be one of {lawer.C2S}")
    return method, float(c2)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("learners", nargs="+", help="METHOD@C2, e.g. CE-LWR@0.005")
    p.add_argument("--out", required=True, help="the reproduction's --out folder for these learners")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    learners = [parse_learner(t) for t in args.learners]
    setting = lawer.SETTINGS["pendulum"]
    with runs_under(args.out):
        for method, c2 in learners:
            t0 = time.perf_counter()
            tag = lawer.pendulum_tag(lawer.FULL, c2)
            try:
                lawer.learn(setting, method, lawer.FULL, args.seed, tag, None, task_overrides={"c2": c2})
            except runloop.RunDirLocked as e:  # another process learns it: go on with the next one
                print(f"{method}@{c2}: skipped, {e}", flush=True)
                continue
            print(f"{method}@{c2}: {time.perf_counter() - t0:.0f} s", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
