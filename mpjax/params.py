"""Flat parameter vectors: ravel/unravel of any pytree, and one box normaliser.

Primitives and planners keep their parameters in structured pytrees (a PMP's θ, a DMP's
weights and gains, a motion template's durations and gains); searches move a flat vector.
This module is the one bridge between the two (DESIGN.md rule 13): a :class:`Layout` ravels a
pytree into a vector and unravels a vector back into the pytree, and a :class:`Box` maps the
vector to and from the unit cube a search works in. A search sees only the flat z; the problem
it evaluates unravels once, with a layout and a box built once (not per sample).

Notation (D entries):

  θ              a parameter pytree (a ``pytree_dataclass``, a tuple or dict of arrays, …)
  x ∈ ℝ^D        its flat vector: the leaves in the pytree's leaf order (a dataclass: its
                 field order), each raveled row-major (``jax.flatten_util.ravel_pytree``)
  [l, h]         a box, l ≤ h elementwise, with a log-scale mask m ∈ {0, 1}^D
  z ∈ [0, 1]^D   the unit (normalised) vector of x:
                   linear dimension (m = 0):        x = l + z (h − l),
                                                    z = (x − l) / (h − l)
                   log-scale dimension (m = 1, l > 0): x = exp(ln l + z (ln h − ln l)),
                                                    z = (ln x − ln l) / (ln h − ln l)
                 a degenerate dimension (h = l) has z = 0 (and x = l for z = 0).

Design:

* **Layouts are static.** A :class:`Layout` records the tree structure, the leaves' shapes and
  dtypes; it is a frozen, hashable dataclass, so it can be a static argument of ``jit`` or be
  closed over, and it is built once per problem (from an example pytree or from
  ``jax.ShapeDtypeStruct`` leaves, without allocating). Raveling is
  ``jax.flatten_util.ravel_pytree`` (its dtype promotion for mixed leaves); unraveling gives
  each leaf its recorded shape and dtype.
* **The log-scale mask is static** (part of the box's tree structure): a box without
  log-scale dimensions evaluates exactly ``l + z * (h − l)``, the operation order the PMP and
  DMP baselines have always used (results stay bit-identical), and one with log dimensions
  pays for logarithms only where the mask asks for them.
* **No clipping.** ``from_unit`` maps any z affinely (z outside [0, 1] lands outside the box);
  the search drivers repair samples into the unit box (:func:`mpjax.search.base.repair`).
* Leading batch axes are allowed on z and x (``(..., D)``); layouts unravel one vector (vmap
  for a population).

References: ``jax.flatten_util.ravel_pytree``; G. Neumann, PhD thesis (TU Graz 2012), §8.5:
CMA-ES searches the parameters normalised to their bounds (spec §5 item 15).
"""

from __future__ import annotations

import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from mpjax._checks import concrete
from mpjax._struct import config_dataclass, pytree_dataclass, static_field

# ---------------------------------------------------------------------------------------------
# Ravel / unravel


def _leaf_shape_dtype(leaf: Any) -> tuple[tuple[int, ...], np.dtype]:
    if isinstance(leaf, jax.ShapeDtypeStruct):
        return tuple(leaf.shape), np.dtype(leaf.dtype)
    return tuple(np.shape(leaf)), np.dtype(jnp.result_type(leaf))


@config_dataclass
class Layout:
    """Where each leaf of a parameter pytree sits in its flat vector (static and hashable).

    Build it with :func:`layout`. ``layout.ravel(tree)`` → x (D,), ``layout.unravel(x)`` → tree.

    Attributes:
      treedef: the pytree structure.
      paths: each leaf's key path (``jax.tree_util.keystr``), for error messages.
      shapes: each leaf's shape, in leaf order.
      dtypes: each leaf's dtype, in leaf order (``unravel`` casts to them).
    """

    treedef: Any
    paths: tuple[str, ...]
    shapes: tuple[tuple[int, ...], ...]
    dtypes: tuple[np.dtype, ...]

    @property
    def sizes(self) -> tuple[int, ...]:
        """Each leaf's number of entries."""
        return tuple(math.prod(s) for s in self.shapes)

    @property
    def size(self) -> int:
        """D, the length of the flat vector."""
        return sum(self.sizes)

    @property
    def dtype(self) -> np.dtype:
        """The flat vector's dtype: the leaves' promoted dtype (float32 for a tree without leaves)."""
        return np.dtype(jnp.result_type(*self.dtypes)) if self.dtypes else np.dtype(np.float32)

    def ravel(self, tree: Any) -> jax.Array:
        """x (D,): the leaves of ``tree`` (this layout's structure and shapes) raveled and concatenated.

        Raises:
          ValueError: ``tree`` has another structure or a leaf has another shape.
        """
        leaves, treedef = jax.tree_util.tree_flatten(tree)
        if treedef != self.treedef:
            raise ValueError(f"tree has structure {treedef}; expected {self.treedef}")
        for path, leaf, shape in zip(self.paths, leaves, self.shapes, strict=True):
            got = _leaf_shape_dtype(leaf)[0]
            if got != shape:
                raise ValueError(f"tree leaf {path or '<root>'} has shape {got}; expected {shape}")
        return ravel_pytree(tree)[0]

    def unravel(self, x: jax.Array) -> Any:
        """The pytree of x (D,): each leaf its slice of x, reshaped (row-major) and cast to its dtype.

        Raises:
          ValueError: x is not of shape (D,).
        """
        x = jnp.asarray(x)
        if x.shape != (self.size,):
            raise ValueError(f"vector has shape {tuple(x.shape)}; expected ({self.size},) for this layout")
        chunks = jax.lax.split(x, self.sizes) if self.shapes else []
        leaves = [c.reshape(s).astype(d) for c, s, d in zip(chunks, self.shapes, self.dtypes, strict=True)]
        return jax.tree_util.tree_unflatten(self.treedef, leaves)


def layout(tree: Any) -> Layout:
    """The :class:`Layout` of a pytree whose leaves are arrays, scalars or ``jax.ShapeDtypeStruct``.

    Only shapes and dtypes are read (no values): ``layout(jax.eval_shape(f, ...))`` or a tree of
    ``ShapeDtypeStruct`` builds one without computing anything.
    """
    with_paths, treedef = jax.tree_util.tree_flatten_with_path(tree)
    shapes, dtypes = [], []
    for _, leaf in with_paths:
        shape, dtype = _leaf_shape_dtype(leaf)
        shapes.append(shape)
        dtypes.append(dtype)
    paths = tuple(jax.tree_util.keystr(p) for p, _ in with_paths)
    return Layout(treedef=treedef, paths=paths, shapes=tuple(shapes), dtypes=tuple(dtypes))


def ravel(tree: Any) -> jax.Array:
    """x (D,) of a pytree: ``jax.flatten_util.ravel_pytree(tree)[0]`` (leaf order, row-major)."""
    return ravel_pytree(tree)[0]


# ---------------------------------------------------------------------------------------------
# The box normaliser


@pytree_dataclass
class Box:
    """A box [low, high] ⊂ ℝ^D with a log-scale mask, and its map to the unit cube (module docstring).

    Build it with :func:`make_box` (vectors) or :func:`tree_box` (pytrees); both validate.

    Attributes:
      low, high: (D,) bounds, low ≤ high (low > 0 in log-scale dimensions).
      log_scale: D Python bools (static: part of the tree structure), True where the
        dimension interpolates in log space.
    """

    low: jax.Array
    high: jax.Array
    log_scale: tuple[bool, ...] = static_field()

    @property
    def size(self) -> int:
        """D."""
        return len(self.log_scale)

    @property
    def dtype(self) -> np.dtype:
        """The dtype of the bounds (:meth:`from_unit` returns it)."""
        return np.dtype(self.low.dtype)

    @property
    def log_mask(self) -> np.ndarray:
        """(D,) bool NumPy mask of the log-scale dimensions."""
        return np.asarray(self.log_scale, bool).reshape(self.size)

    def astype(self, dtype: Any) -> Box:
        """The same box with bounds of ``dtype``."""
        return Box(low=jnp.asarray(self.low, dtype), high=jnp.asarray(self.high, dtype), log_scale=self.log_scale)

    def _bounds(self, ndim: int) -> tuple[jax.Array, jax.Array, np.ndarray]:
        lead = (1,) * (ndim - 1)  # explicit broadcasting (the tests forbid rank promotion)
        d = (self.size,)
        return self.low.reshape(lead + d), self.high.reshape(lead + d), self.log_mask.reshape(lead + d)

    def _check_last(self, name: str, v: jax.Array) -> None:
        if v.ndim < 1 or v.shape[-1] != self.size:
            raise ValueError(f"{name} has shape {tuple(v.shape)}; expected (..., {self.size}) for this box")

    def from_unit(self, z: jax.Array) -> jax.Array:
        """x (..., D) of z (..., D), in the box's dtype: l + z (h − l), log-linear where masked.

        No clipping: z outside [0, 1] maps outside the box.
        """
        z = jnp.asarray(z)
        self._check_last("z", z)
        lo, hi, mask = self._bounds(z.ndim)
        z = z.astype(self.dtype)
        x = lo + z * (hi - lo)  # this operation order is the one results are pinned to
        if mask.any():
            # 1 in the linear dimensions keeps the unused logarithms (and their gradients) finite
            log_lo = jnp.log(jnp.where(mask, lo, 1.0))
            log_hi = jnp.log(jnp.where(mask, hi, 1.0))
            x = jnp.where(mask, jnp.exp(log_lo + z * (log_hi - log_lo)), x)
        return x

    def to_unit(self, x: jax.Array) -> jax.Array:
        """z (..., D) of x (..., D): the inverse of :meth:`from_unit`; 0 in degenerate dimensions.

        In a log-scale dimension an x ≤ 0 has no z (−inf or NaN).
        """
        x = jnp.asarray(x)
        self._check_last("x", x)
        lo, hi, mask = self._bounds(x.ndim)
        offset, width = x - lo, hi - lo
        if mask.any():
            log_lo = jnp.log(jnp.where(mask, lo, 1.0))
            offset = jnp.where(mask, jnp.log(jnp.where(mask, x, 1.0)) - log_lo, offset)
            width = jnp.where(mask, jnp.log(jnp.where(mask, hi, 1.0)) - log_lo, width)
        return jnp.where(width > 0, offset / jnp.where(width > 0, width, 1.0), 0.0)


def _as_mask(name: str, log_scale: Any, d: int) -> tuple[bool, ...]:
    mask = np.asarray(log_scale)
    if mask.dtype != np.bool_:
        raise ValueError(f"{name}={log_scale!r} must be a bool or a sequence of bools")
    if mask.ndim == 0:
        mask = np.full((d,), bool(mask))
    if mask.shape != (d,):
        raise ValueError(f"{name} has shape {mask.shape}; expected () or ({d},)")
    return tuple(bool(m) for m in mask)


def make_box(low: Any, high: Any, log_scale: Any = False, *, n: int | None = None, dtype: Any = None) -> Box:
    """A validated :class:`Box` from (D,) bounds.

    Args:
      low, high: (D,) array-likes (a scalar broadcasts to the other's shape, or to (n,)).
      log_scale: a bool for every dimension or (D,) bools.
      n: D, for two scalar bounds.
      dtype: of the bounds; default theirs if floating, else JAX's default float (float64
        under ``jax_enable_x64``).

    Raises:
      ValueError: shapes that are not one (D,), non-finite bounds, low > high anywhere, or a
        log-scale dimension with low ≤ 0 (concrete bounds only; traced ones pass unchecked).
    """
    low, high = jnp.asarray(low), jnp.asarray(high)
    if dtype is None:
        dtype = jnp.result_type(low, high)
        dtype = dtype if jnp.issubdtype(dtype, jnp.floating) else jnp.result_type(float)
    try:
        shape = jnp.broadcast_shapes(low.shape, high.shape, () if n is None else (n,))
    except ValueError:
        raise ValueError(
            f"box low {tuple(low.shape)} and high {tuple(high.shape)} must be vectors of the same shape (D,)"
            + ("" if n is None else f" with D = n = {n}")
        ) from None
    if len(shape) != 1:
        raise ValueError(
            f"box low {tuple(low.shape)} and high {tuple(high.shape)} must be vectors (D,); pass n= for scalars"
        )
    low, high = jnp.broadcast_to(low.astype(dtype), shape), jnp.broadcast_to(high.astype(dtype), shape)
    mask = _as_mask("log_scale", log_scale, shape[0])
    lo, hi = concrete(low), concrete(high)
    if lo is not None and hi is not None:
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise ValueError(f"box bounds must be finite; got low={lo.tolist()}, high={hi.tolist()}")
        bad = np.flatnonzero(lo > hi)
        if bad.size:
            i = int(bad[0])
            raise ValueError(f"box needs low ≤ high in every dimension; dimension {i} has low={lo[i]} > high={hi[i]}")
        bad = np.flatnonzero(np.asarray(mask) & (lo <= 0))
        if bad.size:
            i = int(bad[0])
            raise ValueError(f"log-scale dimension {i} needs low > 0; got low={lo[i]}")
    return Box(low=low, high=high, log_scale=mask)


def tree_box(low: Any, high: Any, log_scale: Any = None, *, dtype: Any = None) -> tuple[Box, Layout]:
    """The :class:`Box` of parameter pytrees ``low`` ≤ ``high`` and their :class:`Layout`, raveled once.

    ``box, lay = tree_box(low, high)``; then θ = ``lay.unravel(box.from_unit(z))`` for z (D,)
    and z = ``box.to_unit(lay.ravel(θ))``.

    Args:
      low, high: pytrees of one structure and leaf shapes.
      log_scale: None or a bool (every dimension), or a pytree of ``low``'s structure whose
        leaves are bools or bool arrays broadcastable to the leaf's shape.
      dtype: of the bounds (:func:`make_box`).

    Raises:
      ValueError: structures or shapes that differ, and every error of :func:`make_box`.
    """
    lay = layout(low)
    x_low, x_high = lay.ravel(low), lay.ravel(high)
    mask: Any
    if log_scale is None or isinstance(log_scale, bool | np.bool_):
        mask = bool(log_scale)
    else:
        leaves, treedef = jax.tree_util.tree_flatten(log_scale)
        if treedef != lay.treedef:
            raise ValueError(f"log_scale has structure {treedef}; expected that of low, {lay.treedef}")
        parts = []
        for path, leaf, shape in zip(lay.paths, leaves, lay.shapes, strict=True):
            try:
                parts.append(np.broadcast_to(np.asarray(leaf), shape).ravel())
            except ValueError:
                raise ValueError(
                    f"log_scale leaf {path or '<root>'} has shape {np.shape(leaf)}; expected one broadcastable "
                    f"to {shape}"
                ) from None
        mask = np.concatenate(parts) if parts else np.zeros((0,), bool)
    return make_box(x_low, x_high, mask, n=lay.size, dtype=dtype), lay


__all__ = ["Box", "Layout", "layout", "make_box", "ravel", "tree_box"]
