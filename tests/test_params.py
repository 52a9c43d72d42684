"""Flat parameter vectors (mpjax.params): layouts, the box normaliser, jit/vmap, bad input."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mpjax import params as pv
from mpjax._struct import pytree_dataclass


@pytree_dataclass
class _Theta:
    gains: jax.Array  # (2, 3)
    duration: jax.Array  # ()
    offsets: jax.Array  # (2,)


def _theta(dtype=jnp.float32) -> _Theta:
    return _Theta(
        gains=jnp.arange(6, dtype=dtype).reshape(2, 3),
        duration=jnp.asarray(0.5, dtype),
        offsets=jnp.array([7, 8], dtype),
    )


def test_layout_round_trip_follows_field_order_row_major():
    theta = _theta()
    lay = pv.layout(theta)
    assert lay.size == 9 and lay.sizes == (6, 1, 2) and lay.paths == (".gains", ".duration", ".offsets")
    x = lay.ravel(theta)
    np.testing.assert_array_equal(x, [0, 1, 2, 3, 4, 5, 0.5, 7, 8])
    np.testing.assert_array_equal(x, pv.ravel(theta))
    back = lay.unravel(x)
    assert isinstance(back, _Theta) and back.gains.shape == (2, 3) and back.duration.shape == ()
    for a, b in zip(jax.tree_util.tree_leaves(back), jax.tree_util.tree_leaves(theta), strict=True):
        np.testing.assert_array_equal(a, b)
    # built from shapes alone, without values; equal layouts hash alike (a static jit argument)
    spec = jax.tree_util.tree_map(lambda v: jax.ShapeDtypeStruct(v.shape, v.dtype), theta)
    assert pv.layout(spec) == lay and hash(pv.layout(spec)) == hash(lay)


def test_layout_casts_back_to_leaf_dtypes():
    tree = {"n": jnp.arange(2, dtype=jnp.int32), "w": jnp.ones(3, jnp.float32)}
    lay = pv.layout(tree)
    x = lay.ravel(tree)
    assert x.dtype == jnp.float32 and lay.dtype == jnp.float32
    back = lay.unravel(x + 0.25)
    assert back["n"].dtype == jnp.int32 and back["w"].dtype == jnp.float32
    np.testing.assert_array_equal(back["n"], [0, 1])


def test_linear_box_is_the_affine_map_bit_for_bit():
    low, high = jnp.array([-2.0, 0.0, 5.0]), jnp.array([2.0, 100.0, 5.0])  # last dimension degenerate
    box = pv.make_box(low, high)
    z = jnp.array([0.3, 0.71, 0.9])
    np.testing.assert_array_equal(box.from_unit(z), low + z * (high - low))
    np.testing.assert_allclose(box.to_unit(box.from_unit(z)), [0.3, 0.71, 0.0], rtol=1e-6)
    assert float(box.to_unit(box.from_unit(z))[2]) == 0.0  # z = 0 in a degenerate dimension
    zs = jnp.stack([z, 1 - z])  # leading batch axes
    np.testing.assert_array_equal(box.from_unit(zs)[1], box.from_unit(1 - z))


def test_log_scale_interpolates_in_log_space():
    box = pv.make_box([1e-4, -1.0], [1e2, 1.0], log_scale=[True, False])
    x = box.from_unit(jnp.array([0.5, 0.5]))
    np.testing.assert_allclose(x, [1e-1, 0.0], rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(box.to_unit(jnp.array([1e-3, 0.5])), [1 / 6, 0.75], rtol=1e-5)
    np.testing.assert_allclose(box.from_unit(jnp.array([0.0, 1.0])), [1e-4, 1.0], rtol=1e-6)
    g = jax.grad(lambda z: jnp.sum(box.from_unit(z)))(jnp.array([0.5, 0.5]))
    assert np.all(np.isfinite(g))  # the unused logarithms of the linear dimension stay finite


def test_tree_box_ravels_pytree_bounds_once():
    low, high = _theta(), _theta()
    high = high.replace(gains=high.gains + 1.0, duration=jnp.asarray(2.0), offsets=high.offsets * 10)
    box, lay = pv.tree_box(low, high, log_scale=_Theta(gains=False, duration=True, offsets=np.array([True, False])))
    assert box.log_scale == (False,) * 6 + (True, True, False)
    theta = lay.unravel(box.from_unit(jnp.full(9, 0.5)))
    np.testing.assert_allclose(theta.gains, low.gains + 0.5)
    np.testing.assert_allclose(theta.duration, 1.0, rtol=1e-6)  # √(0.5 · 2)
    np.testing.assert_allclose(theta.offsets, [np.sqrt(7 * 70), 44.0], rtol=1e-6)
    np.testing.assert_allclose(box.to_unit(lay.ravel(theta)), np.full(9, 0.5), rtol=1e-5)


def test_jit_and_vmap():
    box, lay = pv.tree_box(_theta(), _theta().replace(gains=jnp.full((2, 3), 9.0), offsets=jnp.array([9.0, 9.0])))

    @jax.jit
    def decode(box, z):  # the box is an argument, its mask static; the layout is closed over
        return jax.vmap(lambda zi: lay.unravel(box.from_unit(zi)))(z)

    z = jax.random.uniform(jax.random.PRNGKey(0), (5, 9))
    thetas = decode(box, z)
    assert thetas.gains.shape == (5, 2, 3) and thetas.duration.shape == (5,)
    np.testing.assert_array_equal(thetas.gains[3], lay.unravel(box.from_unit(z[3])).gains)
    decode(box, z + 0.1)
    assert decode._cache_size() == 1
    assert jax.jit(pv.Layout.unravel, static_argnums=0)(lay, jnp.zeros(9)).gains.shape == (2, 3)


def test_bad_input_raises():
    with pytest.raises(ValueError, match=r"dimension 1 has low=3.0 > high=2.0"):
        pv.make_box([0.0, 3.0], [1.0, 2.0])
    with pytest.raises(ValueError, match=r"log-scale dimension 0 needs low > 0"):
        pv.make_box([0.0, 1.0], [1.0, 2.0], log_scale=True)
    with pytest.raises(ValueError, match="same shape"):
        pv.make_box(np.zeros(2), np.ones(3))
    with pytest.raises(ValueError, match="pass n="):
        pv.make_box(0.0, 1.0)
    with pytest.raises(ValueError, match="finite"):
        pv.make_box([0.0], [np.inf])
    with pytest.raises(ValueError, match=r"log_scale has shape \(3,\)"):
        pv.make_box([0.0, 1.0], [1.0, 2.0], log_scale=[True, False, True])
    box = pv.make_box(0.0, 1.0, n=3)
    with pytest.raises(ValueError, match=r"z has shape \(2,\); expected \(\.\.\., 3\)"):
        box.from_unit(jnp.zeros(2))
    lay = pv.layout(_theta())
    with pytest.raises(ValueError, match=r"vector has shape \(8,\); expected \(9,\)"):
        lay.unravel(jnp.zeros(8))
    with pytest.raises(ValueError, match=r"tree leaf \.offsets has shape \(3,\); expected \(2,\)"):
        lay.ravel(_theta().replace(offsets=jnp.zeros(3)))
    with pytest.raises(ValueError, match="structure"):
        lay.ravel((jnp.zeros(6), jnp.zeros(()), jnp.zeros(2)))
    with pytest.raises(ValueError, match="structure"):
        pv.tree_box(_theta(), {"gains": jnp.zeros((2, 3))})
