"""Tune the reactive grasp controller's detractor gains (spec §8.2 item 13: the texts give none).

Every setting of (ϱ, ρ, ρ_scene) — the scales of the reach field, of the object's (opening)
finger field and of the scene's (closing) finger field — runs the same pairs of
attempts (perturbed designed grasps in cluttered scenes of one object; reactive and its
counterfactual) in one compiled call, the constants carried per attempt. Reported per setting: the
hand–clutter contact rate during the approach, finger–object contacts before the closing, the lift
rate and the mean reward; the counterfactual's contact rate once (it uses no detractor).

Usage: python scripts/grasp_detractor_sweep.py [--object box] [--scenes 4] [--grasps 4]
       [--reach 0.05,0.2,0.5] [--finger 40] [--scene-finger 40,200] [--out results/grasp/detractor-sweep.json]
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from mpjax.grasping import controller
from mpjax.host.bench import code_id, device, versions
from tasks import grasp_scene, grasp_task


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--object", default="box", choices=grasp_scene.OBJECTS)
    parser.add_argument("--scenes", type=int, default=4)
    parser.add_argument("--grasps", type=int, default=4)
    parser.add_argument("--reach", default="0.05,0.2,0.5")
    parser.add_argument("--finger", default="40")
    parser.add_argument("--scene-finger", default="40,200")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="results/grasp/detractor-sweep.json")
    args = parser.parse_args(argv)
    reach = [float(v) for v in args.reach.split(",")]
    finger = [float(v) for v in args.finger.split(",")]
    scene_finger = [float(v) for v in args.scene_finger.split(",")]
    settings = list(itertools.product(reach, finger, scene_finger))

    scenes = [grasp_scene.make_scene(args.object, seed=args.seed * 1000 + s) for s in range(args.scenes)]
    config = grasp_task.controller_config(scenes[0])
    base = grasp_task.default_params(config)
    policy = controller.ReactiveGrasp(config)
    n = args.scenes * args.grasps
    pos, rot, _ = grasp_task.perturbed_grasps(args.seed, args.object, n)
    which = np.repeat(np.arange(args.scenes), args.grasps)
    keys = jax.random.split(jax.random.PRNGKey(args.seed), n)
    # the batch: every setting's n reactive attempts, then the n counterfactuals
    k = len(settings)
    idx = np.concatenate([np.tile(np.arange(n), k), np.arange(n)])
    flags = np.concatenate([np.ones(k * n), np.zeros(n)])
    task, task_axes, scene_edgels = grasp_task.scene_batch(scenes, config, which[idx])
    batch = grasp_task.attempts(scene_edgels, pos[idx], rot[idx], flags)
    gains = np.array([s for s in settings for _ in range(n)] + [settings[0]] * n)
    params = jax.tree.map(lambda x: jnp.broadcast_to(x, (len(idx), *jnp.shape(x))), base)
    params = dataclasses.replace(
        params,
        detractor=dataclasses.replace(
            params.detractor,
            reach_scale=jnp.asarray(gains[:, 0], params.detractor.reach_scale.dtype),
            finger_scale=jnp.asarray(gains[:, 1], params.detractor.finger_scale.dtype),
            scene_finger_scale=jnp.asarray(gains[:, 2], params.detractor.finger_scale.dtype),
        ),
    )
    t0 = time.perf_counter()
    out, _ = grasp_task.run(keys[idx], task, policy, params, batch, task_axes=task_axes, params_batched=True)
    out = jax.tree.map(np.asarray, out)
    wall = time.perf_counter() - t0
    rows = []
    for j, (rs, fs, cs) in enumerate(settings):
        sl = slice(j * n, (j + 1) * n)
        rows.append(
            {
                "reach_scale": rs,
                "finger_scale": fs,
                "scene_finger_scale": cs,
                "clutter_contact": float(out.clutter_contact[sl].mean()),
                "object_contact": float(out.object_contact[sl].mean()),
                "success": float(out.success[sl].mean()),
                "reward": float(out.reward[sl].mean()),
            }
        )
    cf = slice(k * n, (k + 1) * n)
    result = {
        "object": args.object,
        "pairs": n,
        "settings": rows,
        "counterfactual": {
            "clutter_contact": float(out.clutter_contact[cf].mean()),
            "object_contact": float(out.object_contact[cf].mean()),
            "success": float(out.success[cf].mean()),
            "reward": float(out.reward[cf].mean()),
        },
        "wall_s": wall,
        "attempts": len(idx),
        "device": device(),
        "versions": versions(),
        "commit": code_id(),
    }
    print(json.dumps({k: result[k] for k in ("settings", "counterfactual", "wall_s", "attempts")}, indent=1))
    path = Path(args.out)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
