"""Run the MT-Tree trials of ``mpjax reproduce mt-swingup`` (full mode) ahead of the reproduction.

MT-Tree's cost is host time (scikit-learn refits, module docstring of tasks/experiments/mt_rl.py),
so its trials can run on any CPU beforehand. ``mt_rl.learn`` checkpoints each trial group under
``runs/reproduce/mt-rl/swingup-c2=<c₂>/MT-tree/<code id>``. Run it with ``MPJAX_COMMIT=<12 hex>`` and
run the device reproduction with the same value, carrying ``runs/reproduce/mt-rl``: the reproduction
then resumes the finished trials instead of rerunning them.

Usage: MPJAX_COMMIT=<sha12> python scripts/mt_tree_trials.py [--c2 0.005,0.025,0.075] [--seed 0]
"""

from __future__ import annotations

import argparse
import time

from tasks.experiments import mt_rl


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--c2", default=",".join(str(c) for c in mt_rl.FULL.c2s))
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    c2s = [float(c) for c in args.c2.split(",")]
    unknown = [c for c in c2s if c not in mt_rl.FULL.c2s]
    if unknown:
        parser.error(f"--c2 {unknown} not in the full mode's c₂ {mt_rl.FULL.c2s}")
    for c2 in c2s:
        t0 = time.perf_counter()
        out = mt_rl.learn(mt_rl.SWINGUP, "tree", mt_rl.FULL, args.seed, f"swingup-c2={c2}", c2=c2)
        print(f"c₂ {c2}: best {mt_rl.best(out):.1f} (trial mean), {time.perf_counter() - t0:.0f} s", flush=True)


if __name__ == "__main__":
    main()
