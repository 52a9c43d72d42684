"""Driver of ``tests/test_sharding.py``: the four sharded workloads at tiny sizes on 4 forced host devices.

Run as a script in a fresh interpreter (the device count is fixed when jax starts):

    XLA_FLAGS=--xla_force_host_platform_device_count=4 JAX_PLATFORMS=cpu python tests/sharding_driver.py

For each workload of :data:`benchmarks.scaling.TINY` (a ``balance-4link`` rollout, one PMP/CMA
generation, one VIP step's sampling, one CGB grasp-learning trial batch) it runs the
one-device program and the program sharded over all 4 devices, and prints one JSON line per
workload: its name, the devices of the sharded result and the agreement
(:func:`benchmarks.scaling.compare`), and the agreement of a second run of each program with
its first (same seed: bit-identical, issue 26 item 5); the test asserts the tolerances. Then one line for
:func:`auto_mesh_inside_jit` and one for :func:`rollout_padded_with_early_exit`. One interpreter for all
pays JAX's start-up once.
"""

from __future__ import annotations

import json
import sys

import jax

from benchmarks import scaling
from mpjax import sharding


def auto_mesh_inside_jit() -> dict:
    """``rollout_batch``'s default ``mesh="auto"`` traced inside a caller's ``jit`` with an input
    committed to one device (as eager GP factors are): it must run (a constraint onto all 4
    devices would be refused) and equal ``mesh=None`` (the same program)."""
    from mpjax import policies
    from mpjax import rollout as ro
    from tasks import registry

    task = registry.make("pendulum-swingup", horizon=20)
    params = jax.device_put(policies.uniform_params(task), jax.devices()[0])  # committed to device 0
    keys = ro.episode_keys(jax.random.PRNGKey(0), 6)

    def returns(mesh):
        run = lambda p, k: ro.rollout_batch(k, task, policies.uniform_random, p, record="summary", mesh=mesh)  # noqa: E731
        return jax.jit(run)(params, keys).episode_return

    out = returns("auto")
    return {"workload": "rollout-auto-in-jit", "devices_used": scaling.devices_used(out)} | scaling.compare(
        returns(None), out
    )


def rollout_padded_with_early_exit() -> dict:
    """``rollout_batch`` sharded over 4 devices with a batch that is not a multiple of 4 (padded),
    on a task that falls (the early exit's "all ended?" is an all-reduce over the devices) and one
    that does not, against ``mesh=None`` and against ``compile_rollout``'s full record; measured
    here, asserted by tests/test_sharding.py (formerly a subprocess of its own in test_rollout)."""
    import numpy as np

    from mpjax import policies
    from mpjax import rollout as ro
    from tasks import registry

    out: dict = {"workload": "rollout-padded-early-exit", "float_max_rel": 0.0, "int_mismatches": 0}
    for name, config in (("via-point", {}), ("balance-4link", {"integrator": "euler", "substeps": 1})):
        task = registry.make(name, horizon=60, **config)
        params = policies.uniform_params(task)
        keys = ro.episode_keys(jax.random.PRNGKey(7), 10)  # 10 is not a multiple of 4: padded
        sharded = ro.rollout_batch(keys, task, policies.uniform_random, params)
        plain = ro.rollout_batch(keys, task, policies.uniform_random, params, mesh=None)
        compiled = ro.compile_rollout(task, policies.uniform_random, record="full")(keys, params)
        pairs = [*zip(jax.tree.leaves(sharded), jax.tree.leaves(plain), strict=True)]
        pairs.append((compiled.states.x, plain.states.x))
        for a, b in pairs:
            a, b = np.asarray(a), np.asarray(b)
            if np.issubdtype(a.dtype, np.floating):
                # XLA:CPU vectorises sin/cos differently for other per-device batch sizes: float32 rounding
                err = np.abs(a - b) / (1e-5 + 1e-5 * np.abs(b))
                out["float_max_rel"] = max(out["float_max_rel"], float(np.nanmax(err, initial=0.0)))
            else:
                out["int_mismatches"] += int((a != b).sum())
        big = ro.rollout_batch(ro.episode_keys(jax.random.PRNGKey(7), 8), task, policies.uniform_random, params)
        out[f"{name}_devices"] = len(big.episode_return.sharding.device_set)
        out[f"{name}_max_length"] = int(sharded.length.max())
    return out


def main() -> int:
    mesh = sharding.default_mesh()
    if mesh is None or mesh.devices.size != 4:
        print(json.dumps({"error": f"expected 4 devices, got {jax.devices()}"}))
        return 1
    names = sys.argv[1:] or list(scaling.TINY)
    for name in names:
        build = scaling.TINY[name]
        one, many = build(None), build(mesh)
        out_one, out_many = scaling.run_both(one, many, mesh)
        record = {"workload": name, "case": one.name, "devices_used": scaling.devices_used(out_many)}
        rtol, atol = scaling.TOLERANCE[name]
        record |= scaling.compare(one.view(out_one), one.view(out_many), rtol, atol)
        # same seed, same 4 devices -> bit-identical (issue 26 item 5; one device: the quick
        # reproductions' repeated runs, tests/reliability/test_kill_resume.py)
        again = jax.block_until_ready(jax.jit(many.fn)(*sharding.place_replicated(many.args, mesh)))
        record["repeat_4_devices"] = scaling.compare(one.view(out_many), one.view(again))
        print(json.dumps(record), flush=True)
    if not sys.argv[1:]:
        print(json.dumps(auto_mesh_inside_jit()), flush=True)
        print(json.dumps(rollout_padded_with_early_exit()), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
