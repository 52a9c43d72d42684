"""The best return a fixed motion-template sequence can reach (explains the mt-rl swing-up misses).

For each sequence of the swing-up library (allowed by A(σ), ending in the balancer m5), CMA-ES
(``mpjax.search``, λ = 64) searches the sequence's template parameters inside the learner's
parameter boxes (``Setting.low``/``high``; coordinates scaled to [0, 1], σ₀ = 0.25, started at the
learner's initial policy mean), from the task's start state, deterministic dynamics. Each
(sequence, seed) is one compiled ``lax.scan`` over generations, vmapped over seeds. The best
return found is a lower bound on what the library can do with that sequence, to set beside what
the learners reach (``results/reproduce/mt-swingup*/``).

Usage: python scripts/mt_template_optimum.py [--setting swingup2] [--c2 0.075] [--generations 300]
                                             [--seeds 4] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import time

import jax
import jax.numpy as jnp
import numpy as np

from mpjax.host.bench import commit, device, versions
from mpjax.primitives import smdp
from mpjax.search import base as search
from mpjax.search import cmaes
from tasks.experiments import mt_rl

SEQUENCES = (
    ("m0", "m5"),
    ("m0", "m3", "m4", "m5"),
    ("m0", "m3", "m4", "m1", "m2", "m5"),
    ("m0", "m3", "m4", "m1", "m2", "m3", "m4", "m5"),
)


def setting_and_task(name: str, c2: float | None):
    setting = mt_rl.SWINGUP if name == "swingup" else mt_rl._swingup2_setting()
    return setting, setting.make_task(**({} if c2 is None else {"c2": c2}))


def best_return(setting, task, sequence: tuple[str, ...], generations: int, seeds: int) -> dict:
    lib = setting.library
    idx = [lib.index(n) for n in sequence]
    sizes = [lib.param_sizes[i] for i in idx]
    low = np.concatenate([np.asarray(setting.low[i], np.float64) for i in idx])
    high = np.concatenate([np.asarray(setting.high[i], np.float64) for i in idx])
    mean0 = np.concatenate([np.asarray(setting.init_mean[i], np.float64) for i in idx])
    span = np.where(high > low, high - low, 1.0)
    ec = smdp.ExecutorConfig(max_segments=setting.max_segments)
    w_pad = lib.n_params

    def schedule(z):  # z (n,) in [0, 1] -> the sequence's parameters
        w = jnp.asarray(low, jnp.float32) + jnp.clip(z, 0.0, 1.0) * jnp.asarray(span, jnp.float32)
        rows, o = [], 0
        for k in sizes:
            rows.append(jnp.concatenate([w[o : o + k], jnp.zeros((w_pad - k,), w.dtype)]))
            o += k
        return smdp.Schedule(templates=jnp.asarray(idx, jnp.int32), params=jnp.stack(rows))

    def objective(z):  # (λ, n) -> (λ,) undiscounted returns
        keys = jax.random.split(jax.random.PRNGKey(0), z.shape[0])
        ep = smdp.run_episodes(
            keys, task, lib, smdp.fixed_schedule, jax.vmap(schedule)(z), params_batched=True, config=ec
        )
        return ep.trajectory.episode_return

    n = len(low)
    config = cmaes.Config(n=n, popsize=64)
    params = cmaes.default_params(config, sigma0=0.25)
    bounds = search.make_bounds(np.zeros(n), np.ones(n))
    start = jnp.asarray(np.clip((mean0 - low) / span, 0.0, 1.0), jnp.float32)

    def one(key):
        res = search.minimize(
            key, "cmaes", objective, start, config, params, generations, bounds=bounds, maximize=True, batched=True
        )
        return res.best_f, res.best_x

    t0 = time.perf_counter()
    f, x = jax.jit(jax.vmap(one))(jax.random.split(jax.random.PRNGKey(1), seeds))
    f = np.asarray(jax.block_until_ready(f))
    best = int(np.argmax(f))
    w = low + np.clip(np.asarray(x[best]), 0, 1) * span
    return {
        "sequence": " ".join(sequence),
        "best_return": float(f[best]),
        "returns_per_seed": [float(v) for v in f],
        "best_params": [float(v) for v in w],
        "episodes_per_seed": generations * config.popsize,
        "wall_s": time.perf_counter() - t0,
    }


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--setting", default="swingup2", choices=("swingup", "swingup2"))
    parser.add_argument("--c2", type=float, default=None, help="the task's torque weight (default: the task's)")
    parser.add_argument("--generations", type=int, default=300)
    parser.add_argument("--seeds", type=int, default=4)
    parser.add_argument("--json", default=None)
    args = parser.parse_args(argv)
    if args.generations < 1 or args.seeds < 1:
        parser.error(f"--generations={args.generations} and --seeds={args.seeds} must be ≥ 1")
    setting, task = setting_and_task(args.setting, args.c2)
    rows = []
    for seq in SEQUENCES:
        rows.append(best_return(setting, task, seq, args.generations, args.seeds))
        r = rows[-1]
        print(f"{r['sequence']:<28} best {r['best_return']:9.1f}  per seed {np.round(r['returns_per_seed'], 1)}"
              f"  ({r['wall_s']:.0f} s)", flush=True)  # fmt: skip
    out = {
        "setting": args.setting,
        "task": setting.task,
        "c2": args.c2,
        "generations": args.generations,
        "seeds": args.seeds,
        "rows": rows,
        "device": device(),
        "versions": versions(),
        "commit": commit(),
    }
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)
    return out


if __name__ == "__main__":
    main()
