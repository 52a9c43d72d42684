"""A DMP on the via-point task, learned by CMA-ES (thesis Ch. 8, Fig. 8.4's DMP-CMA).

The same run as ``mpjax train --task via-point --representation dmp --method cmaes``, as Python:
θ = [w (10 weights), k_pos, k_vel] of Table 8.2's DMP, normalised to Table 8.3's box, tracked by
q̈_des = k_pos (y − q) + k_vel (ẏ − q̇) on the noisy point mass (σ = 20); CMA-ES (σ₀ = 0.05, the
exploration rate of thesis §8.5) learns θ from the mean cost of 20 rollouts per sample. All trials
of a generation are one compiled call; the run loop shows the best and mean cost, writes
``metrics.jsonl``, TensorBoard events and checkpoints, and ``--resume`` continues a run.

Usage: python scripts/train_dmp_via_point.py [--quick] [--trials N] [--generations G] [--run-dir DIR] [--resume]

``--quick`` is the smoke run of the tests (10-step episodes, 2 trials × 4 generations of 6
samples, one rollout each): it checks the pipeline, it learns nothing.
"""

from __future__ import annotations

import argparse
import sys

from tasks.experiments import train


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="smoke run (seconds)")
    parser.add_argument("--trials", type=int, default=4)
    parser.add_argument("--generations", type=int, default=100)
    parser.add_argument("--run-dir", default="runs/train/dmp-via-point")
    parser.add_argument("--resume", action="store_true")
    args = parser.parse_args(argv)

    overrides = {
        "task": "via-point",
        "representation": "dmp",
        "method": "cmaes",
        "trials": args.trials,
        "generations": args.generations,
        "output.run_dir": args.run_dir,
    }
    if args.quick:
        overrides |= train.quick_overrides("via-point")
    config = train.resolve({}, overrides)  # the per-task defaults, then these overrides (checked)
    compiled, result = train.run(config, resume=args.resume)
    train.print_summary(config, compiled, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
