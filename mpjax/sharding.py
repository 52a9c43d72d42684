"""Sharding a leading batch axis over devices: the one home of mpjax's mesh and padding helpers.

Notation: B rows of a batch axis (the episodes of a rollout, the λ samples of a generation, the
trials of a learner, the runs of a study), P devices on a 1-D mesh, B' = P ⌈B / P⌉ the padded
size, b = B' / P the rows per device.

mpjax's scale-out is XLA's SPMD partitioner, not a process pool (DESIGN.md, Scale-out). A
computation that is **row-wise** along a leading axis — a vmapped single-instance core, as every
batched entry point of mpjax is — is spread over the devices by placing that axis of its inputs
on a 1-D :class:`jax.sharding.Mesh` (``NamedSharding(mesh, PartitionSpec(axis))``) and letting
``jit`` propagate the placement through the program; the shared inputs are replicated. Nothing
else changes: no shard-local code, no hand-written collectives (a reduction over the sharded axis,
such as the rollout's "all episodes ended?" or a CMA-ES update over the λ costs, becomes an
all-reduce or all-gather that XLA inserts).

* :func:`default_mesh`, :func:`resolve_mesh`: the ``mesh="auto" | None | Mesh`` option of every
  sharded entry point. ``"auto"`` is all local devices along one axis when there are several
  (None with one: the single-device program, unchanged), ``None`` no sharding, a ``Mesh`` must be
  1-D. With ``jax.distributed`` initialised, pass a mesh over ``jax.devices()`` (all processes'
  devices) to shard over hosts: ``"auto"`` stays on the local devices. Where ``"auto"`` is a
  *default* (:func:`mpjax.rollout.rollout_batch`), a call traced inside the caller's ``jit`` keeps
  the caller's placement (:func:`traced`): the constraint is for a caller who asks for it.
* :func:`pad_rows`: B rows to B' by repeating the last row. A copy of a real row, not zeros:
  its results are finite and are dropped, where a zero row could make a planner iterate to its
  limit or a rollout non-finite (the padding's cost is that of real rows).
* :func:`place_rows`, :func:`place_replicated`: onto the mesh — ``jax.device_put`` for concrete
  arrays, ``lax.with_sharding_constraint`` under a trace: inside ``jit`` a ``device_put`` to a
  :class:`~jax.sharding.NamedSharding` does not constrain the partitioner (measured, jax 0.10
  on 4 forced host devices: the program's parameter stayed ``{replicated}`` and every device ran
  all rows), a sharding constraint does. Under ``jit`` an input committed to one device cannot
  be constrained onto the mesh (JAX refuses the mix of device sets): place such inputs on the
  mesh before the call (:func:`place_replicated`; the rows of each device are then sliced
  locally, no transfer).
* :func:`map_rows`: ``fn`` over the leading axis of a pytree, sharded, by ``"vmap"`` (all rows
  in lock-step) or ``"map"`` (``lax.map``: rows one after another, each to its own iteration
  count). ``lax.map`` scans its axis, which the partitioner cannot split, so under a mesh the
  axis is reshaped to (P, b): a vmap over the P device blocks (sharded) of a ``lax.map`` over
  each block's b rows. The blocks then run in lock-step row by row (a ``while_loop`` in ``fn``
  runs, at row k, to the largest iteration count of the P blocks' k-th rows).
* :func:`vmap_sharded`: ``jit(vmap(fn))`` with its leading axis padded, sharded and the
  padding dropped — independent trials of any learner over the devices.

**Equality with one device.** A row's operations do not depend on the sharding, and neither do
its random numbers where they are derived per row (``jax.random.split(key, B)[i]`` does not
depend on B under ``jax_threefry_partitionable``, the default since jax 0.5; the padding rows
are copies and come last). But XLA compiles another program for another per-device batch size
and may vectorise or fuse an op differently (XLA:CPU's sin/cos, a dot's accumulation order), so
floating-point results agree to rounding — float32 rtol ≈ 10⁻⁵ for one rollout or one plan —
not bit for bit; integers, booleans and argmins agree exactly unless a rounding difference
flips a comparison (an iterative solver stopping one iteration apart). Each sharded entry point
states its tolerance.

References: JAX, "Distributed arrays and automatic parallelization" (``jax.sharding``,
``jax.lax.with_sharding_constraint``); GSPMD (Xu et al. 2021) and Shardy, XLA's partitioners.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Literal

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from mpjax.types import PyTree

BATCH_AXIS = "batch"
MeshArg = Mesh | Literal["auto"] | None
BATCHINGS = ("vmap", "map")
_TRACER = getattr(jax.core, "Tracer", None)  # None: a jax without it; then always the constraint


def default_mesh(axis_name: str = BATCH_AXIS) -> Mesh | None:
    """A 1-D mesh over all local devices along ``axis_name``, or None with a single device."""
    devices = jax.local_devices()
    return Mesh(np.asarray(devices), (axis_name,)) if len(devices) > 1 else None


def resolve_mesh(mesh: Any, axis_name: str = BATCH_AXIS) -> Mesh | None:
    """The mesh that ``mesh`` (``"auto"``, None or a 1-D :class:`~jax.sharding.Mesh`) names.

    ``"auto"`` is :func:`default_mesh` along ``axis_name`` (None with one local device).

    Raises:
      ValueError: ``mesh`` is none of these, or a mesh with other than one axis.
    """
    if isinstance(mesh, str) and mesh == "auto":
        return default_mesh(axis_name)
    if mesh is None:
        return None
    if not isinstance(mesh, Mesh):
        raise ValueError(f"mesh={mesh!r} is not known; allowed: 'auto', None or a 1-D jax.sharding.Mesh")
    if len(mesh.axis_names) != 1:
        raise ValueError(f"mesh must be 1-D; got axes {mesh.axis_names}")
    return mesh


def traced(tree: PyTree) -> bool:
    """Whether any leaf of ``tree`` is a tracer (the call is being traced, e.g. inside ``jit``)."""
    return _TRACER is not None and any(isinstance(x, _TRACER) for x in jax.tree.leaves(tree))


def padding(n: int, mesh: Mesh | None) -> int:
    """Rows to add to ``n`` for a multiple of the mesh's device count (0 without a mesh)."""
    return 0 if mesh is None else (-n) % mesh.devices.size


def pad_rows(tree: PyTree, pad: int) -> PyTree:
    """Every leaf of ``tree`` (leading axis B) with its last row repeated ``pad`` times."""
    if not pad:
        return tree

    def one(x):
        xp = np if isinstance(x, np.ndarray) else jnp  # host data stays on the host (a multi-process put)
        return xp.concatenate([x, xp.repeat(x[-1:], pad, axis=0)])

    return jax.tree.map(one, tree)


def drop_rows(tree: PyTree, n: int, pad: int) -> PyTree:
    """The first ``n`` rows of every leaf (the padding of :func:`pad_rows` dropped)."""
    return jax.tree.map(lambda x: x[:n], tree) if pad else tree


def _place(x: Any, sharding: NamedSharding) -> Any:
    if _TRACER is None or isinstance(x, _TRACER):
        return jax.lax.with_sharding_constraint(x, sharding)
    return jax.device_put(x, sharding)


def place_rows(tree: PyTree, mesh: Mesh) -> PyTree:
    """``tree``'s leaves with their leading axis sharded over ``mesh`` (its length a multiple of
    the device count: pad first); a constraint under a trace (module docstring)."""
    sharded = NamedSharding(mesh, PartitionSpec(mesh.axis_names[0]))
    return jax.tree.map(lambda x: _place(x, sharded), tree)


def place_replicated(tree: PyTree, mesh: Mesh) -> PyTree:
    """``tree``'s leaves replicated on every device of ``mesh``."""
    replicated = NamedSharding(mesh, PartitionSpec())
    return jax.tree.map(lambda x: _place(x, replicated), tree)


def _rows(tree: PyTree, what: str) -> int:
    sizes = {int(jnp.shape(x)[0]) if jnp.ndim(x) else -1 for x in jax.tree.leaves(tree)}
    if len(sizes) != 1 or -1 in sizes:
        shown = sorted("scalar" if n < 0 else str(n) for n in sizes)
        raise ValueError(f"{what} needs one leading axis of the same size on every leaf; got sizes {shown}")
    return sizes.pop()


def map_rows(fn: Callable[[PyTree], PyTree], xs: PyTree, mesh: Any = None, batching: str = "vmap") -> PyTree:
    """``fn`` over the leading axis of the pytree ``xs`` (B rows), sharded over ``mesh``.

    Args:
      fn: one row's computation (the leaves of ``xs`` without their leading axis).
      xs: a pytree whose leaves share a leading axis of B rows.
      mesh: ``"auto"``, None or a 1-D mesh (:func:`resolve_mesh`).
      batching: ``"vmap"`` (lock-step) or ``"map"`` (one row after another; under a mesh one
        ``lax.map`` per device block, module docstring).

    Returns:
      ``fn``'s outputs stacked along a leading (B,) axis (sharded along it under a mesh).

    Raises:
      ValueError: an unknown ``batching`` or ``mesh``, or leaves of different leading sizes.
    """
    if batching not in BATCHINGS:
        raise ValueError(f"batching={batching!r} is not known; allowed: {', '.join(BATCHINGS)}")
    mesh = resolve_mesh(mesh)
    if mesh is None:
        return jax.vmap(fn)(xs) if batching == "vmap" else jax.lax.map(fn, xs)
    n = _rows(xs, "xs")
    pad = padding(n, mesh)
    xs = place_rows(pad_rows(xs, pad), mesh)
    if batching == "vmap":
        out = jax.vmap(fn)(xs)
    else:
        devices = mesh.devices.size
        blocks = place_rows(jax.tree.map(lambda x: x.reshape(devices, -1, *x.shape[1:]), xs), mesh)
        out = jax.vmap(lambda block: jax.lax.map(fn, block))(blocks)
        out = jax.tree.map(lambda x: x.reshape(-1, *x.shape[2:]), out)
    return drop_rows(place_rows(out, mesh), n, pad)


def _axes_flags(in_axes: Any, args: tuple) -> list[bool]:
    """One bool per positional argument: batched (in_axes 0) or shared (None)."""
    axes = (in_axes,) * len(args) if not isinstance(in_axes, tuple | list) else tuple(in_axes)
    if len(axes) != len(args) or any(a not in (0, None) for a in axes):
        raise ValueError(
            f"in_axes={in_axes!r} must be 0, None or a tuple of 0/None with one entry per argument ({len(args)})"
        )
    return [a == 0 for a in axes]


def vmap_sharded(fn: Callable[..., Any], mesh: Any = "auto", in_axes: Any = 0) -> Callable[..., Any]:
    """``jit(vmap(fn, in_axes))`` with the leading axis of its batched arguments sharded over ``mesh``.

    For independent instances of a learner (trials: carries and keys with a leading (T,) axis).
    The batched arguments are padded to a multiple of the device count (:func:`pad_rows`) and
    placed on the mesh, the shared ones replicated; the padding rows are dropped from every
    output. The program is compiled once per argument shape, as ``jit`` compiles it. Results equal
    the unsharded ``jit(vmap(fn))`` to rounding (module docstring, Equality).

    Args:
      fn: one instance's computation.
      mesh: ``"auto"``, None or a 1-D mesh (:func:`resolve_mesh`), resolved at the first call.
      in_axes: 0 (every argument batched), or a tuple of 0 / None per positional argument (None:
        shared by all instances, not padded).

    Returns:
      ``call(*args)`` -> the outputs of ``vmap(fn)`` with a leading (T,) axis.
    """
    jitted = jax.jit(jax.vmap(fn, in_axes=in_axes))

    def call(*args: Any) -> Any:
        flags = _axes_flags(in_axes, args)
        resolved = resolve_mesh(mesh)
        if resolved is None:
            return jitted(*args)
        batched = [a for a, f in zip(args, flags, strict=True) if f]
        if not batched:
            raise ValueError(f"in_axes={in_axes!r} batches no argument: nothing to shard")
        n = _rows(batched, "the batched arguments")
        pad = padding(n, resolved)
        placed = [
            place_rows(pad_rows(a, pad), resolved) if f else place_replicated(a, resolved)
            for a, f in zip(args, flags, strict=True)
        ]
        return drop_rows(jitted(*placed), n, pad)

    return call


__all__ = [
    "BATCHINGS",
    "BATCH_AXIS",
    "MeshArg",
    "default_mesh",
    "drop_rows",
    "map_rows",
    "pad_rows",
    "padding",
    "place_replicated",
    "place_rows",
    "resolve_mesh",
    "traced",
    "vmap_sharded",
]
