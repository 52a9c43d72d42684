"""Why the learned DMP-CMA of ``pmp-via-point`` misses the thesis (issue 24 item 2): the basis centres.

The reproduction places the DMP's K = 10 basis centres equally spaced in the phase s (the thesis:
"equally spaced in the range of s"). With Table 8.2's τ = 0.1, α_s = 1 the phase falls to
s(0.5 s) = e⁻⁵, so eight of the ten centres sit in the first 0.2 s and two cover the via-point at
0.3 s and the goal. This script learns DMP-CMA exactly as the reproduction does (same bounds,
σ₀ = 0.05, the thesis' budgets of 10⁴ noise-free and 2·10⁵ noisy episodes, 15 trials, the same
seeds), once with the phase-spaced centres and once with centres equally spaced in time, and
prints the final costs (mean, 95 % interval over trials, per-trial values). The thesis reports
DMP-CMA ≈ PMP-CMA without noise (inset 600–1400) and 1876 ± 131 with noise.

Usage: ``python scripts/dmp_centres_via_point.py [--trials 15] [--quick] [--out results/compare/...json]``
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from mpjax.host.claims import Spread
from mpjax.planning import dmp_baseline as db
from mpjax.search import cmaes
from tasks import dmp_presets, registry
from tasks.experiments._ch8 import Learner, learn

# setting: (control noise std, None = the task default σ = 20; rollouts per evaluation; episodes per trial)
BUDGETS = {"no-noise": (0.0, 1, 10_000), "noise": (None, 20, 200_000)}


def dmp_cma(task, centers: str, n_rollouts: int) -> Learner:
    cfg, params = dmp_presets.via_point_setup(task, centers=centers)
    return Learner(
        name=f"DMP-CMA ({centers})",
        method="cmaes",
        n=cfg.n_params,
        mean=np.asarray(db.initial_mean(cfg)),
        sigma0=dmp_presets.EXPLORATION_RATE_VIA_POINT,
        evaluate=db.make_evaluate(task, cfg, params, n_rollouts),
        bounds=db.search_bounds(cfg),
        rollouts_per_sample=n_rollouts,
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=15)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quick", action="store_true", help="budgets ÷ 20 (a smoke test)")
    ap.add_argument("--out", default="results/compare/dmp-centres-via-point.json")
    args = ap.parse_args(argv)
    rows = []
    for setting, (noise, n_rollouts, budget) in BUDGETS.items():
        task = registry.make("via-point") if noise is None else registry.make("via-point", control_noise_std=noise)
        for centers in ("phase", "time"):
            learner = dmp_cma(task, centers, n_rollouts)
            popsize = cmaes.default_popsize(learner.n)
            gens = max(2, (budget // (20 if args.quick else 1)) // (popsize * n_rollouts))
            t0 = time.perf_counter()
            curve = learn(learner, args.trials, gens, args.seed, f"dmp-centres-{setting}-{args.trials}", chunk=20)
            finals = np.asarray(curve["best"][-1], dtype=float)
            sp = Spread.of(finals)
            row = {
                "setting": setting,
                "centers": centers,
                "episodes": float(curve["episodes"][-1]),
                "final_mean": sp.mean,
                "final_ci95": list(sp.interval()),
                "finals": finals.tolist(),
                "wall_s": time.perf_counter() - t0,
            }
            rows.append(row)
            print(f"{setting:9s} {centers:6s} final {sp.text('.0f')}  per trial {np.round(np.sort(finals)).tolist()}")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"trials": args.trials, "seed": args.seed, "quick": args.quick, "rows": rows}, indent=1))
    print(f"written to {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
