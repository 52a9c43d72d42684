"""PI² on a DMP's weights: the via-point task (thesis Ch. 8–9, Fig. 8.4's DMP-PI²).

The same run as ``mpjax train --task via-point --representation dmp --method pi2``, as Python:
PI² is step-based, so it learns the DMP's weights w alone (the gains fixed at k_pos = 100,
k_vel = 20) from per-step records of noisy rollouts: each rollout executes the tracked DMP with
w + ε, ε ~ N(0, σ²) held for the episode (σ = 0.05 · the width of w's box), and PI² averages the
ε weighted by the exponentiated cost-to-go at every step (Theodorou et al. 2010). All trials
of a generation are one compiled call; the run loop shows the best and mean cost, writes
``metrics.jsonl``, TensorBoard events and checkpoints, and ``--resume`` continues a run.

Usage: python scripts/train_pi2_dmp.py [--quick] [--trials N] [--generations G] [--run-dir DIR] [--resume]

``--quick`` is the smoke run of the tests (10-step episodes, 2 trials × 4 generations of 6
rollouts): it checks the pipeline, it learns nothing.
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
    parser.add_argument("--run-dir", default="runs/train/pi2-dmp")
    parser.add_argument("--resume", action="store_true")
    args = parser.parse_args(argv)

    overrides = {
        "task": "via-point",
        "representation": "dmp",
        "method": "pi2",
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
