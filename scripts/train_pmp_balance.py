"""Planning movement primitives on the 4-link balancer, learned by CMA-ES (thesis Ch. 8, Fig. 8.9).

The same run as ``mpjax train --task balance-4link --representation pmp --method cmaes``, as
Python: a PMP's θ (2 phases: a via-point posture, its duration, the phases' state and control
precisions; 29 numbers normalised to Table 8.7's box) is planned by AICO on the true model into
a time-varying linear feedback controller, executed on the pushed, noisy balancer, and CMA-ES
(σ₀ = 0.1 on the normalised θ, thesis §8.5) learns θ from the rollouts' costs. All trials of a
generation are one compiled call; the run loop shows the best and mean cost, writes
``metrics.jsonl``, TensorBoard events and checkpoints, and ``--resume`` continues a run.

Usage: python scripts/train_pmp_balance.py [--quick] [--trials N] [--generations G] [--run-dir DIR] [--resume]

``--quick`` is a smoke run (20-step episodes, 3 AICO iterations, 2 trials × 4 generations): it
checks the pipeline, it learns nothing. ``--task via-point`` runs the PMP of the via-point task
instead (thesis Fig. 8.4; the tests run its quick form: the balancer's planner takes a minute to
compile on a 2-core CPU).
"""

from __future__ import annotations

import argparse
import sys

from tasks.experiments import train


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="smoke run (seconds)")
    parser.add_argument("--task", default="balance-4link", choices=("balance-4link", "via-point"), help="a PMP set-up")
    parser.add_argument("--trials", type=int, default=4)
    parser.add_argument("--generations", type=int, default=100)
    parser.add_argument("--run-dir", default="runs/train/pmp-balance4")
    parser.add_argument("--resume", action="store_true")
    args = parser.parse_args(argv)

    overrides = {
        "task": args.task,
        "representation": "pmp",
        "method": "cmaes",
        "trials": args.trials,
        "generations": args.generations,
        "output.run_dir": args.run_dir,
    }
    if args.quick:
        overrides |= train.quick_overrides(args.task) | {"pmp.aico_iterations": 3}
    config = train.resolve({}, overrides)  # the per-task defaults, then these overrides (checked)
    compiled, result = train.run(config, resume=args.resume)
    train.print_summary(config, compiled, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
