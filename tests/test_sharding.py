"""mpjax.sharding: the mesh option, padding and placement; the four learner workloads on 4 devices.

The in-process tests run on the suite's one CPU device (a 1-device mesh still takes the sharded
code path: placement, constraints, blocked map). The 4-device test runs
``tests/sharding_driver.py`` in one fresh interpreter with
``XLA_FLAGS=--xla_force_host_platform_device_count=4`` (the device count is fixed when jax
starts) and checks each workload's sharded result against its one-device result within
:data:`benchmarks.scaling.TOLERANCE`, that the sharded result lives on all 4 devices, and that
a second run of the sharded program with the same seed is bit-identical to the first.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.sharding import Mesh

from mpjax import sharding
from tests.conftest import with_fusion_emitters

ROOT = Path(__file__).resolve().parents[1]


def one_device_mesh() -> Mesh:
    return Mesh(np.asarray(jax.devices()[:1]), ("batch",))


def test_resolve_mesh():
    assert sharding.resolve_mesh(None) is None
    assert sharding.resolve_mesh("auto") is None  # one local device: the single-device program
    mesh = one_device_mesh()
    assert sharding.resolve_mesh(mesh) is mesh
    with pytest.raises(ValueError, match=r"mesh='all' is not known; allowed: 'auto', None"):
        sharding.resolve_mesh("all")
    with pytest.raises(ValueError, match="mesh must be 1-D; got axes"):
        sharding.resolve_mesh(Mesh(np.asarray(jax.devices()[:1]).reshape(1, 1), ("a", "b")))


def test_pad_and_drop_rows():
    x = {"a": jnp.arange(6.0).reshape(3, 2), "b": np.arange(3)}
    padded = sharding.pad_rows(x, 2)
    np.testing.assert_array_equal(padded["a"], [[0, 1], [2, 3], [4, 5], [4, 5], [4, 5]])
    assert isinstance(padded["b"], np.ndarray)  # host data stays on the host
    np.testing.assert_array_equal(padded["b"], [0, 1, 2, 2, 2])
    back = sharding.drop_rows(padded, 3, 2)
    np.testing.assert_array_equal(back["a"], x["a"])
    assert sharding.pad_rows(x, 0) is x and sharding.drop_rows(x, 3, 0) is x
    assert sharding.padding(10, None) == 0 and sharding.padding(10, one_device_mesh()) == 0


def _row(x):
    # a while_loop with a row-dependent trip count, as AICO's or CGB's stopping test
    return jax.lax.while_loop(lambda c: c[1] < x, lambda c: (c[0] + jnp.sin(c[1]), c[1] + 1.0), (0.0, 0.0))[0]


@pytest.mark.parametrize("batching", sharding.BATCHINGS)
def test_map_rows_on_a_mesh_equals_vmap(batching):
    xs = jnp.asarray([3.0, 1.0, 4.0, 1.0, 5.0])
    want = jax.vmap(_row)(xs)
    for mesh in (None, one_device_mesh()):
        got = jax.jit(lambda v, m=mesh: sharding.map_rows(_row, v, m, batching))(xs)
        np.testing.assert_array_equal(got, want)
    with pytest.raises(ValueError, match="batching='scan' is not known; allowed: vmap, map"):
        sharding.map_rows(_row, xs, None, "scan")
    with pytest.raises(ValueError, match="xs needs one leading axis of the same size"):
        sharding.map_rows(lambda t: t[0] + t[1], (xs, xs[:3]), one_device_mesh())


def test_vmap_sharded():
    def fn(x, scale):
        return {"y": _row(x) * scale}

    xs = jnp.asarray([2.0, 3.0, 1.0])
    want = jax.vmap(fn, in_axes=(0, None))(xs, 2.0)
    for mesh in (None, "auto", one_device_mesh()):
        got = sharding.vmap_sharded(fn, mesh, in_axes=(0, None))(xs, 2.0)
        np.testing.assert_array_equal(got["y"], want["y"])
    inside = jax.jit(lambda v: sharding.vmap_sharded(fn, one_device_mesh(), (0, None))(v, 2.0))(xs)
    np.testing.assert_array_equal(inside["y"], want["y"])
    with pytest.raises(ValueError, match=r"in_axes=\(0, 1\) must be 0, None or a tuple"):
        sharding.vmap_sharded(fn, one_device_mesh(), in_axes=(0, 1))(xs, 2.0)
    with pytest.raises(ValueError, match="batches no argument"):
        sharding.vmap_sharded(fn, one_device_mesh(), in_axes=(None, None))(xs, 2.0)


def test_learner_mesh_options_are_validated():
    from mpjax.planning import aico
    from mpjax.search import vip

    with pytest.raises(ValueError, match="mesh='gpu' is not known"):
        aico.map_problems(_row, jnp.ones(2), "vmap", mesh="gpu")
    config = vip.Config(situation_dim=1, param_dim=2, capacity=4, projection="M")
    with pytest.raises(ValueError, match="mesh='gpu' is not known"):
        vip.step(
            jax.random.PRNGKey(0),
            vip.empty_history(config),
            lambda k: jnp.zeros(1),
            lambda k, w: jnp.sum(w, axis=1),
            config,
            vip.default_params(config),
            3,
            mesh="gpu",
        )


def test_four_workloads_on_four_devices():
    from benchmarks.scaling import TOLERANCE

    flags = with_fusion_emitters(os.environ.get("XLA_FLAGS", ""))  # the agreement users get (conftest)
    env = {**os.environ, "XLA_FLAGS": f"{flags} --xla_force_host_platform_device_count=4"}
    env["JAX_PLATFORMS"] = "cpu"
    proc = subprocess.run(
        [sys.executable, str(ROOT / "tests" / "sharding_driver.py")],
        capture_output=True,
        text=True,
        env=env,
        cwd=ROOT,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    records = {r["workload"]: r for r in map(json.loads, proc.stdout.strip().splitlines())}
    padded = records.pop("rollout-padded-early-exit")  # a batch of 10 on 4 devices; the early exit's all-reduce
    assert padded["float_max_rel"] <= 1.0 and padded["int_mismatches"] == 0, padded
    assert padded["via-point_devices"] == padded["balance-4link_devices"] == 4, padded
    assert padded["balance-4link_max_length"] <= 45, padded  # the balancer falls: the last chunks are skipped
    auto = records.pop("rollout-auto-in-jit")  # the default mesh inside a caller's jit: unchanged
    assert auto["devices_used"] == 1 and auto["max_tolerance_ratio"] == 0.0 and auto["int_mismatches"] == 0, auto
    assert set(records) == set(TOLERANCE), records
    for name, r in records.items():
        assert r["devices_used"] == 4, r  # the sharded result lives on all 4 devices
        assert r["int_mismatches"] == 0, r  # lengths, flags, counts exactly
        assert r["max_tolerance_ratio"] <= 1.0, (name, TOLERANCE[name], r)
        again = r["repeat_4_devices"]  # the sharded program again, same seed: bit-identical (issue 26)
        assert again["max_tolerance_ratio"] == 0.0 and again["int_mismatches"] == 0, (name, r)
