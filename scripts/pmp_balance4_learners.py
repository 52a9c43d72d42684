"""Learn selected learners of the full ``pmp-balance4`` reproduction in this process, so that
several can learn at once (one process each, sharing a GPU) instead of one after another.

``mpjax reproduce pmp-balance4 --out DIR`` learns DMP-CMA, DMP-PI², PMP-CMA and PMP-CMA on the
LWR model in turn; on one H100 the last two alone take ≈ 25 min (357 s and 1091 s at c597b7a),
most of a session's device time. This script learns the chosen ones, checkpointed and resumable
exactly as the reproduction does (the same run folders, seeds, configs and precision,
``MPJAX_PMP_BALANCE4_DTYPE``): with the same ``--out`` the reproduction then finds them done and
only re-evaluates, judges and reports. A learner another process holds is skipped.

Usage (``LWR`` names ``PMP-CMA (LWR model)``)::

    MPJAX_COMMIT=<sha> python scripts/pmp_balance4_learners.py --out runs/reproduce PMP-CMA LWR
"""

from __future__ import annotations

import argparse

from mpjax.cli import single_threaded_eigen
from tasks.experiments import learn_unless_held, runs_under
from tasks.experiments import pmp_balance4 as pb4

ALIASES = {"LWR": "PMP-CMA (LWR model)"}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("learners", nargs="+", help=f"of {', '.join(pb4.LEARNERS)} (LWR for the last)")
    p.add_argument("--out", required=True, help="the reproduction's --out folder")
    p.add_argument("--trials", type=int, default=20, help="as the reproduction's --trials (default 20)")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    names = [ALIASES.get(n, n) for n in args.learners]
    for n in names:
        if n not in pb4.LEARNERS:
            p.error(f"learner={n!r} is not known; allowed: {', '.join(pb4.LEARNERS)} or LWR")
    single_threaded_eigen()  # as `mpjax reproduce` does (the XLA CPU pool deadlock)
    dtype = pb4.plan_dtype()
    tag = f"{pb4.run_name('analytic')}-{args.trials}"  # the reproduction's run folder
    with pb4.precision(dtype), runs_under(args.out):
        task = pb4.make_task(dtype=dtype)
        task_dmp = pb4.make_task(dtype="float32")
        episodes = pb4.episodes_per_trial(quick=False)
        for name in names:
            learn_unless_held(
                name,
                lambda: pb4.learn_learner(name, task, task_dmp, args.trials, episodes, args.seed, False, tag),
                f" ({dtype})",
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
