"""Learn selected learners of the full ``lawer`` reproduction, so that they can run in parallel
processes (one per core) instead of one after another.

``mpjax reproduce lawer-pendulum --out DIR`` learns every method at every c₂ one after another in
one process; on a 2-core machine the four methods × two c₂ × 10 trials take most of a day, CE-LWR
the longest (and the acrobot's and puddle worlds' CE-Tree runs longer still). This script learns
a chosen subset, in the given order, checkpointed and resumable exactly as the reproduction does
(same run folders, seeds and configs): with the same ``--out`` the reproduction then finds every
learner done and only judges, plots and reports; ``--partial`` of the reproduction reports
whatever has finished meanwhile. Several processes may share one ``--out``: a learner another
process holds is skipped. A learner is ``METHOD@C2`` (the pendulum part at c₂) or
``METHOD@SETTING`` (``acrobot``, ``puddle-2d``, ``puddle-3d``: LAWER and CE-Tree only).

Usage::

    MPJAX_COMMIT=<sha> taskset -c 1 python scripts/lawer_learners.py --out runs/lawer-a \\
        LAWER@0.005 LAWER@0.025 CE-Tree@0.005 CE-Tree@0.025 LAWER@acrobot
"""

from __future__ import annotations

import argparse

from mpjax.cli import single_threaded_eigen
from tasks.experiments import lawer, learn_unless_held, runs_under

SETTINGS = ("acrobot", "puddle-2d", "puddle-3d")  # besides the pendulum's c₂ values


def parse_learner(text: str) -> tuple[str, str, dict]:
    """``METHOD@C2`` or ``METHOD@SETTING`` -> (method, setting key, task overrides); ValueError
    naming what is allowed."""
    method, sep, where = text.partition("@")
    if not sep or method not in lawer.METHODS:
        raise ValueError(f"learner={text!r} must be METHOD@WHERE with METHOD one of {', '.join(lawer.METHODS)}")
    if where in SETTINGS:
        if method not in ("LAWER", "CE-Tree"):
            raise ValueError(f"learner={text!r}: on {where} the study runs LAWER and CE-Tree only")
        return method, where, {}
    try:
        c2 = float(where)
    except ValueError:
        c2 = None
    if c2 not in lawer.C2S:
        raise ValueError(f"learner={text!r}: WHERE must be a c2 of {lawer.C2S} or one of {', '.join(SETTINGS)}")
    return method, "pendulum", {"c2": c2}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("learners", nargs="+", help="METHOD@C2 or METHOD@SETTING, e.g. CE-LWR@0.005, CE-Tree@acrobot")
    p.add_argument("--out", required=True, help="the reproduction's --out folder for these learners")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    learners = [(t, *parse_learner(t)) for t in args.learners]
    # as `mpjax reproduce` does (mpjax.cli.single_threaded_eigen: XLA's multi-threaded Eigen pool
    # deadlocked long CPU reproductions); set before the first computation starts the backend.
    # The trials learned this session (2026-12-25) ran without it: each trial is independent, so
    # a folder may hold trials of both (float rounding of the matrix products only).
    single_threaded_eigen()
    with runs_under(args.out):
        for text, method, key, overrides in learners:
            if key == "pendulum":
                tag = lawer.pendulum_tag(lawer.FULL, overrides["c2"])
            else:
                tag = lawer.setting_tag(lawer.FULL, key)
            setting = lawer.SETTINGS[key]
            learn_unless_held(
                text, lambda: lawer.learn(setting, method, lawer.FULL, args.seed, tag, None, task_overrides=overrides)
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
