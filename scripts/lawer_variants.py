"""Why LAWER misses on the acrobot and on the 3-D puddle world (issue 24 item 3): readings the
thesis leaves open, each learned as the full study learns LAWER (``lawer.FULL``: acrobot 8 cycles
of 25 + 25 episodes, L = 100; puddle world 8 cycles of 20 + 20, L = 50; τ = 4, K = 256 neighbours).

Acrobot (``--setting acrobot``): in the study LAWER's greedy policy reaches the top in every
trial but does not stay there (``mpjax reproduce lawer-acrobot``: the steps near upright in the
last episode). Suspects:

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
* ``tau-2``, ``tau-1``: the other way, the τ that steadies LAWER in the puddle worlds.

3-D puddle world (``--setting puddle-3d``): LAWER's trial-mean greedy return peaks after the
third cycle (−61) and ends at −248, worse than its first (``mpjax reproduce lawer-puddle``): it
does not hold what it learned. Suspects:

* ``dense``: the thesis' exact kernels (``lawer.Config(kernel="dense")``, every sample weighted)
  instead of our K = 256 nearest neighbours: in 6-D a query's 256 neighbours may sit on one side.
* ``lower-bound``: V bounded below as well as above (``lawer.Config(lower_bound=True)``): the
  pendulum's collapse (module docstring of tasks/experiments/lawer.py) was a downward divergence
  of V that this bound stops.
* ``neighbours-1024``: K = 1024 instead of 256 (the middle way to ``dense``).
* ``tau-16``, ``tau-2``, ``tau-1``: τ = 16, 2 or 1 instead of 4 (as on the acrobot; the pendulum's τ sweep finds
  τ = 1, 2 within 25 % of the best): a lower τ spreads the advantage weights of the policy's
  local regression over more samples.

2-D puddle world (``--setting puddle-2d``, ``tau-2``): no claim misses there, but LAWER's
trial-mean greedy return falls from −63 (cycle 2) to −264 (cycle 5) and back to −75: the same τ?

The JSON keeps the variants of earlier invocations (one variant per call can be added).

Prints and writes per variant the greedy returns per cycle and the final return; of the last
episode also, on the acrobot, the highest |θ₁| and the steps within 0.5 rad of upright, in the
puddle world the steps against a wall. One acrobot
trial is ≈ 400 s on one core of the 2-core CPU.

Usage: ``MPJAX_COMMIT=<sha> python scripts/lawer_variants.py [--setting acrobot|puddle-2d|puddle-3d]
[--trials 1] [--runs DIR] [--out results/compare/lawer-SETTING-variants.json] [VARIANT ...]``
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

ACROBOT, PUDDLE_2D, PUDDLE_3D = (lawer.SETTINGS[k] for k in ("acrobot", "puddle-2d", "puddle-3d"))
VARIANTS = {  # setting key -> variant -> (setting, task overrides, lawer.learn keywords)
    "acrobot": {
        "goal-origin": (ACROBOT, {"angle_origin": "goal"}, {}),
        "metric-interleaved": (dataclasses.replace(ACROBOT, state_metric=(20.0, 10.0, 23.6, 10.5)), {}, {}),
        "neighbours-1024": (ACROBOT, {}, {"neighbours": 1024}),
        "inertia-1": (ACROBOT, {"model.i1": 1.0, "model.i2": 1.0}, {}),
        "tau-16": (ACROBOT, {}, {"tau": 16.0}),
        "tau-2": (ACROBOT, {}, {"tau": 2.0}),
        "tau-1": (ACROBOT, {}, {"tau": 1.0}),
    },
    "puddle-2d": {  # (no miss here, but LAWER's 2-D curve falls from -63 to -264 and back: the same τ?)
        "tau-2": (PUDDLE_2D, {}, {"tau": 2.0}),
    },
    "puddle-3d": {
        "dense": (PUDDLE_3D, {}, {"kernel": "dense"}),
        "lower-bound": (PUDDLE_3D, {}, {"lower_bound": True}),
        "neighbours-1024": (PUDDLE_3D, {}, {"neighbours": 1024}),
        "tau-16": (PUDDLE_3D, {}, {"tau": 16.0}),
        "tau-1": (PUDDLE_3D, {}, {"tau": 1.0}),
        "tau-2": (PUDDLE_3D, {}, {"tau": 2.0}),
    },
}


def summary(out: dict, setting: str, origin: str) -> dict:
    """The greedy returns per cycle and the final ones; of the last greedy episode also, on the
    acrobot, the highest |θ₁| and the steps near upright, in a puddle world the steps against a wall."""
    row = {
        "trials": len(out["return"]),
        "returns": np.asarray(out["return"]).round(1).tolist(),
        "final": np.asarray(out["return"])[:, -1].round(1).tolist(),
    }
    obs = np.asarray(out["observations"])[:, -1]  # (trials, T, ds): the last greedy episode
    if setting != "acrobot":  # a puddle world: the steps against the arena's wall
        return row | {"at_wall": [lawer.steps_at_wall(o) for o in obs]}
    if origin == "goal":  # back to θ₁ from the bottom for lawer.steps_up
        obs = obs.copy()
        obs[..., 0] = np.angle(np.exp(1j * (obs[..., 0] + np.pi)))
    return row | {
        "top": np.abs(obs[..., 0]).max(axis=-1).round(3).tolist(),
        "steps_up": [lawer.steps_up(o) for o in obs],
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("variants", nargs="*", help="variants of the setting (default all of them)")
    p.add_argument("--setting", default="acrobot", choices=tuple(VARIANTS))
    p.add_argument("--trials", type=int, default=1)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--runs", default="runs/compare", help="checkpoints (resumable)")
    p.add_argument("--out", help="default lawer.variants_path(SETTING): results/compare/lawer-SETTING-variants.json")
    args = p.parse_args(argv)
    known = VARIANTS[args.setting]
    for v in args.variants:
        if v not in known:
            p.error(f"variant={v!r} is not known on {args.setting}; allowed: {', '.join(known)}")
    out_path = Path(args.out) if args.out else lawer.variants_path(args.setting)
    single_threaded_eigen()  # as `mpjax reproduce` does (the XLA CPU pool deadlock)
    rows = {}
    with runs_under(args.runs):
        for v in args.variants or list(known):
            setting, overrides, kw = known[v]
            t0 = time.perf_counter()
            tag = f"{args.setting}-{v}"
            out = lawer.learn(setting, "LAWER", lawer.FULL, args.seed, tag, args.trials, task_overrides=overrides, **kw)
            row = summary(out, args.setting, overrides.get("angle_origin", "bottom")) | {
                "wall_s": round(time.perf_counter() - t0, 1),
                "commit": commit(),
            }
            rows[v] = row
            print(v, json.dumps(row), flush=True)
    # merged into the rows of earlier invocations (read now: another invocation may have written)
    results = json.loads(out_path.read_text()) if out_path.exists() else {"variants": {}}
    results["variants"] |= rows
    results |= {"seed": args.seed}
    out_path.parent.mkdir(parents=True, exist_ok=True)
    out_path.write_text(json.dumps(results, indent=1))
    print(f"written to {out_path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
