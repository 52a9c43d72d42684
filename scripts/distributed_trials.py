"""Independent learning trials sharded across processes (hosts) with ``jax.distributed``.

mpjax's multi-host story is the one of a single host (DESIGN.md, Scale-out): XLA's SPMD
partitioner over a mesh, here a 1-D :class:`jax.sharding.Mesh` over **all processes' devices**
(``jax.devices()`` once ``jax.distributed.initialize`` has connected them; ``"auto"`` meshes stay on
the local devices). Every process runs this same script with its own ``--process-id``; each builds
the same inputs, the trial axis is padded to a multiple of the global device count and sharded
(:func:`mpjax.sharding.vmap_sharded`), and one compiled program runs the T trials — T / P per
device, no communication between trials — whose outputs are gathered onto every process
(``out_shardings`` replicated: one all-gather, over gloo on CPUs, NCCL on GPUs). Process 0 writes
the results.

A trial here is a PMP learning run on the thesis' via-point task (Ch. 8): G CMA-ES generations of
λ samples, each planned by AICO and executed in n noisy rollouts, as ``benchmarks.pmp_generation``
builds one generation (a ``lax.scan`` over the generations inside the trial); trial t starts from
``split(PRNGKey(seed), T)[t]`` and its generation g uses ``split(key_t, G)[g]``, so a trial's
result does not depend on how the trials are spread. Without ``--coordinator`` the script runs as
one process (on its local devices: ``--devices 1`` for the plain one-device program), the
reference of a multi-process run: the results equal it to float32 rounding (another per-device
batch size may round differently; :mod:`mpjax.sharding`, Equality; ``--check`` computes and
compares it in process 0).

Usage, two processes on one machine (the test, ``tests/test_distributed_trials.py``)::

    python scripts/distributed_trials.py --coordinator 127.0.0.1:12355 --num-processes 2 \\
        --process-id 0 --out runs/distributed.json &
    python scripts/distributed_trials.py --coordinator 127.0.0.1:12355 --num-processes 2 \\
        --process-id 1

and on several hosts the same with the coordinator's address (process 0's host, a free port) and
each host's id; on a GPU cluster each process drives its local GPUs (one process per host).
``--trials T --generations G --popsize λ --rollouts n --seed S`` size the work (defaults: the
thesis' 15 trials of 20 rollouts per sample, G = 5, λ = CMA's default 10). The output JSON holds
per trial the final CMA-ES mean and step size and the best cost per generation, the device and
process counts, and with ``--check`` the largest difference from the one-device reference.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import jax
import numpy as np


def _parse(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--coordinator", default=None, help="HOST:PORT of process 0 (omit: one process)")
    parser.add_argument("--num-processes", type=int, default=1)
    parser.add_argument("--process-id", type=int, default=0)
    parser.add_argument("--trials", type=int, default=15)
    parser.add_argument("--generations", type=int, default=5)
    parser.add_argument("--popsize", type=int, default=None, help="λ (default: CMA-ES's 4 + ⌊3 ln D⌋)")
    parser.add_argument("--rollouts", type=int, default=20, help="n noisy rollouts per sample")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--devices", type=int, default=None, help="one process: use only this many local devices")
    parser.add_argument("--check", action="store_true", help="process 0 also runs the one-device reference")
    parser.add_argument("--out", default=None, help="JSON file written by process 0")
    args = parser.parse_args(argv)
    for name in ("num_processes", "trials", "generations", "rollouts"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')}={getattr(args, name)} must be ≥ 1")
    if not 0 <= args.process_id < args.num_processes:
        parser.error(f"--process-id={args.process_id} must be in [0, {args.num_processes})")
    if args.coordinator is None and args.num_processes != 1:
        parser.error(f"--num-processes={args.num_processes} needs --coordinator HOST:PORT")
    if args.coordinator is not None and args.devices is not None:
        parser.error("--devices is for one process; several use every device of every process")
    return args


def trial_fn(generations: int, popsize: int | None, rollouts: int):
    """(``trial(carry, key) -> (carry, best_f (G,))``: one PMP learning run, its problem setup)."""
    from benchmarks import pmp_generation as pg

    setup = pg.via_point(rollouts=rollouts, popsize=popsize)
    generation = pg._generation_fn(setup)

    def trial(carry, key):
        carry, metrics = jax.lax.scan(generation, carry, jax.random.split(key, generations))
        return carry, metrics["best_f"]

    return trial, setup


def _summary(carry, best_f) -> dict:
    from mpjax.search import cmaes

    return {
        "mean": np.asarray(jax.vmap(cmaes.center)(carry.state)).tolist(),
        "sigma": np.asarray(carry.state.sigma).tolist(),
        "best_f": np.asarray(best_f).tolist(),
    }


def main(argv: list[str] | None = None) -> int:
    args = _parse(argv)
    if args.coordinator is not None:
        # before anything touches a backend: connects the processes, after which jax.devices()
        # lists every process's devices (jax.local_devices() this one's)
        jax.distributed.initialize(args.coordinator, num_processes=args.num_processes, process_id=args.process_id)
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    from benchmarks import pmp_generation as pg
    from benchmarks.scaling import compare
    from mpjax import sharding

    devices = jax.devices() if args.coordinator is not None else jax.local_devices()[: args.devices]
    mesh = Mesh(np.asarray(devices), ("trials",))
    trial, setup = trial_fn(args.generations, args.popsize, args.rollouts)
    # host (NumPy) inputs, the same in every process, put on every device of the mesh (small:
    # T carries and keys); inside the program vmap_sharded pads the trial axis and constrains it
    # onto the mesh, so each device slices its rows locally
    carries = jax.tree.map(np.asarray, pg._carries(setup, args.trials))
    keys = np.asarray(jax.random.split(jax.random.PRNGKey(args.seed), args.trials))
    batched = sharding.vmap_sharded(trial, mesh)
    gathered = NamedSharding(mesh, PartitionSpec())  # every process holds all T results
    run = jax.jit(lambda c, k: batched(c, k), out_shardings=gathered)
    t0 = time.perf_counter()
    carry, best_f = jax.block_until_ready(run(*sharding.place_replicated((carries, keys), mesh)))
    wall = time.perf_counter() - t0  # compile included: one call
    result = {
        "processes": jax.process_count(),
        "devices": len(devices),
        "local_devices": len(jax.local_devices()),
        "trials": args.trials,
        "generations": args.generations,
        "wall_s": wall,
        **_summary(carry, best_f),
    }
    if args.check and jax.process_index() == 0:
        local = jax.jit(jax.vmap(trial))  # the one-device program on this process's first device
        ref_carry, ref_best = jax.block_until_ready(local(carries, keys))
        result["check"] = compare(_summary(ref_carry, ref_best), _summary(carry, best_f), 1e-4, 1e-4)
    print(
        f"process {jax.process_index()}/{jax.process_count()}: {args.trials} trials on {len(devices)} devices "
        f"in {wall:.1f} s; best cost per trial {np.round(np.asarray(best_f)[:, -1], 1).tolist()}",
        flush=True,
    )
    if args.out and jax.process_index() == 0:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
