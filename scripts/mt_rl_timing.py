"""Time one learning cycle of each mt-rl method at the full mode's sizes (plans the device calls of
``mpjax reproduce mt-swingup``): compile + first cycle, then the median of the next cycles.

Usage: python scripts/mt_rl_timing.py [--cycles 3] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import jax

from mpjax.host.bench import commit, device, versions
from mpjax.primitives import smdp
from mpjax.value import mt_fqi
from tasks.experiments import mt_rl


def time_cycles(kernel: str, cycles: int, tree_trials: int = 1) -> dict:
    mode, setting = mt_rl.FULL, mt_rl.SWINGUP
    cfg = mt_rl.learner_config(setting, mode, kernel)
    params, task, lib = setting.params(), setting.make_task(c2=0.075), setting.library
    ec = smdp.ExecutorConfig(max_segments=setting.max_segments)
    trials = mode.trials if kernel == "gauss" else tree_trials
    one = mt_fqi.init_learner(cfg, params, lib, task)
    learners = jax.tree.map(lambda x: jax.numpy.stack([x] * trials), one)
    times, best = [], []
    for c in range(cycles):
        keys = jax.random.split(jax.random.PRNGKey(c), trials)
        t0 = time.perf_counter()
        learners, m = mt_fqi.cycle_batch(keys, task, lib, cfg, params, learners, mode.episodes, executor_config=ec)
        jax.block_until_ready(m)
        times.append(time.perf_counter() - t0)
        best.append(float(m["greedy_return"].mean()))
        print(kernel, c, f"{times[-1]:.2f} s", best[-1], flush=True)
    return {
        "kernel": kernel,
        "trials": trials,
        "first_s": times[0],
        "cycle_s": statistics.median(times[1:]),
        "greedy": best,
    }


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--cycles", type=int, default=3)
    parser.add_argument("--kernels", default="gauss,tree")
    parser.add_argument("--tree-trials", type=int, default=1, help="MT-Tree trials side by side (host threads)")
    parser.add_argument("--json", default=None)
    args = parser.parse_args(argv)
    rows = [time_cycles(k, args.cycles, args.tree_trials) for k in args.kernels.split(",")]
    out = {"device": device(), "versions": versions(), "commit": commit(), "mode": "full", "rows": rows}
    print(json.dumps(out, indent=1))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
