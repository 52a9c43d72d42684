"""Why LAWER does not end above CE-Tree on the acrobot (issue 24 item 3): two readings the
thesis leaves open, each learned as the full study learns LAWER (8 cycles of 25 + 25 episodes,
L = 100, τ = 4, K = 256 neighbours).

In the study LAWER's greedy policy reaches the top in every trial but does not stay there
(``mpjax reproduce lawer-acrobot``: the steps near upright in the last episode). Two suspects:

* ``goal-origin``: θ₁ is observed from the bottom (Sutton & Barto), so the upright goal θ₁ = ±π
  sits on the angle wrap, where a kernel regression sees two far-apart states; here θ₁ is
  observed from the goal (the wrap at the bottom, as the pendulum's θ from the top):
  the task's ``angle_origin="goal"``.
* ``metric-interleaved``: D = diag(20, 23.6, 10, 10.5) read as (θ₁, θ̇₁, θ₂, θ̇₂) instead of
  (θ₁, θ₂, θ̇₁, θ̇₂) (the thesis does not give the state order).
* ``neighbours-1024``: LAWER's kernels truncated to K = 1024 nearest samples instead of 256 (ours,
  not the thesis': its kernels are exact; the acrobot's data set grows to 40 000 samples).
* ``inertia-1``: Sutton & Barto's link inertia I = 1 kg·m² kept at l = 0.5 m (ours: uniform rods,
  I = m l²/12 = 1/48; the thesis gives neither): a far slower acrobot.
* ``tau-16``: LAWER's greediness τ = 16 instead of 4 (u = exp(τĀ)): the weighted regression
  averages fewer actions, so the policy's torques are closer to the bang-bang ones a balance at
  the top may need (LAWER's torques are the smoothest of the four methods).

The JSON keeps the variants of earlier invocations (one variant per call can be added).

Prints and writes per variant the greedy returns per cycle, the final return, the highest |θ₁|
and the steps within 0.5 rad of upright in the last episode. One trial is ≈ 400 s on one core of
the 2-core CPU.

Usage: ``MPJAX_COMMIT=<sha> python scripts/lawer_acrobot_variants.py [--trials 1] [--runs DIR]
[--out results/compare/lawer-acrobot-variants.json] [VARIANT ...]``
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np

from mpjax.cli import single_threaded_eigen
from mpjax.host.bench import commit
from tasks.experiments import lawer, runs_under

BASE = lawer.SETTINGS["acrobot"]
VARIANTS = {  # (setting, task overrides, lawer.learn keywords)
    "goal-origin": (BASE, {"angle_origin": "goal"}, {}),
    "metric-interleaved": (dataclasses.replace(BASE, state_metric=(20.0, 10.0, 23.6, 10.5)), {}, {}),
    "neighbours-1024": (BASE, {}, {"neighbours": 1024}),
    "inertia-1": (BASE, {"model.i1": 1.0, "model.i2": 1.0}, {}),
    "tau-16": (BASE, {}, {"tau": 16.0}),
}


def summary(out: dict, origin: str) -> dict:
    obs = np.asarray(out["observations"])[:, -1]  # (trials, T, 4): the last greedy episode
    if origin == "goal":  # back to θ₁ from the bottom for lawer.steps_up
        obs = obs.copy()
        obs[..., 0] = np.angle(np.exp(1j * (obs[..., 0] + np.pi)))
    return {
        "returns": np.asarray(out["return"]).round(1).tolist(),
        "final": np.asarray(out["return"])[:, -1].round(1).tolist(),
        "top": np.abs(obs[..., 0]).max(axis=-1).round(3).tolist(),
        "steps_up": [lawer.steps_up(o) for o in obs],
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("variants", nargs="*", default=list(VARIANTS), help=f"of {', '.join(VARIANTS)} (default all)")
    p.add_argument("--trials", type=int, default=1)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--runs", default="runs/compare", help="checkpoints (resumable)")
    p.add_argument("--out", default="results/compare/lawer-acrobot-variants.json")
    args = p.parse_args(argv)
    for v in args.variants:
        if v not in VARIANTS:
            p.error(f"variant={v!r} is not known; allowed: {', '.join(VARIANTS)}")
    single_threaded_eigen()  # as `mpjax reproduce` does (the XLA CPU pool deadlock)
    rows = {}
    with runs_under(args.runs):
        for v in args.variants:
            setting, overrides, kw = VARIANTS[v]
            t0 = time.perf_counter()
            tag = f"acrobot-{v}"
            out = lawer.learn(setting, "LAWER", lawer.FULL, args.seed, tag, args.trials, task_overrides=overrides, **kw)
            row = summary(out, overrides.get("angle_origin", "bottom")) | {
                "wall_s": round(time.perf_counter() - t0, 1),
                "commit": commit(),
            }
            rows[v] = row
            print(v, json.dumps(row), flush=True)
    # merged into the rows of earlier invocations (read now: another invocation may have written)
    out_path = Path(args.out)
    results = json.loads(out_path.read_text()) if out_path.exists() else {"variants": {}}
    results["variants"] |= rows
    results |= {"trials": args.trials, "seed": args.seed}
    out_path.parent.mkdir(parents=True, exist_ok=True)
    out_path.write_text(json.dumps(results, indent=1))
    print(f"written to {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
