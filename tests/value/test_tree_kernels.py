"""The Extra-Trees kernel (thesis Eq. 7.5): export = sklearn's trees, leaves = sklearn's apply, kernel
properties, the segment-sum product = the dense product, single-leaf cases, vmap/compile-once, bad input."""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mpjax.value import tree_kernels as tk
from mpjax.value.lawer_kernels import moment_columns
from tests.conftest import float64

N, D, M, N_MIN, CAP = 120, 2, 6, 3, 240


@partial(jax.jit, static_argnames="cap")
def _ops(forest, queries, x, valid, cols, cap=CAP):
    """Everything the tests read of one forest, in one compiled program (shared by the tests)."""
    lq, lx = tk.leaves(forest, queries), tk.leaves(forest, x)
    return {
        "lq": lq,
        "lx": lx,
        "w_xx": tk.kernel_matrix(lx, lx),
        "w_qx": tk.kernel_matrix(lq, lx),
        "sums": tk.weighted_sums(lq, lx, valid, cols, cap),
        "rho": tk.row_sums(lq, lx, valid, cap),
    }


@pytest.fixture(scope="module")
def data():
    """A buffer of N rows (every 7th invalid), an sklearn forest on its valid rows, its export and _ops."""
    rng = np.random.default_rng(0)
    x = rng.uniform(-1, 1, (N, D))
    y = np.sin(3 * x[:, 0]) + x[:, 1] ** 2
    valid = np.arange(N) % 7 != 3
    model = tk.regressor(n_trees=M, n_min=N_MIN, seed=1).fit(x[valid], y[valid])
    forest = tk.fit_forest(x, y, valid, n_trees=M, n_min=N_MIN, seed=1, node_capacity=CAP)
    queries = np.concatenate([x, rng.uniform(-1.5, 1.5, (40, D))])  # data points and fresh states
    u = rng.uniform(0.1, 1.0, N)
    cols = np.asarray(jax.jit(moment_columns)(x, y[:, None], u))  # (N, P): what the LAWER fits sum
    ops = _ops(forest, queries, x, valid, cols)
    return {
        "x": x,
        "y": y,
        "valid": valid,
        "model": model,
        "forest": forest,
        "queries": queries,
        "cols": cols,
        "ops": jax.tree.map(np.asarray, ops),
    }


def test_fit_forest_exports_sklearns_trees_with_thresholds_rounded_down(data):
    forest, model = data["forest"], data["model"]
    assert forest.left.shape == forest.threshold.shape == (M, CAP) and forest.left.dtype == jnp.int32
    assert forest.threshold.dtype == jnp.float32 and (forest.n_trees, forest.node_capacity) == (M, CAP)
    f = jax.tree.map(np.asarray, forest)
    for k, est in enumerate(model.estimators_):
        t, n = est.tree_, est.tree_.node_count
        assert f.n_nodes[k] == n
        np.testing.assert_array_equal(f.left[k, :n], t.children_left)
        np.testing.assert_array_equal(f.right[k, :n], t.children_right)
        assert np.all(f.left[k, n:] == -1) and np.all(f.right[k, n:] == -1)
        split = t.children_left != -1
        np.testing.assert_array_equal(f.feature[k, :n][split], t.feature[split])
        th = f.threshold[k, :n][split]
        above = np.nextafter(th, np.float32(np.inf)).astype(np.float64)
        assert np.all(th.astype(np.float64) <= t.threshold[split]) and np.all(above > t.threshold[split])


def test_leaves_equal_sklearn_apply_also_for_nan_and_under_x64(data, monkeypatch):
    forest, model = data["forest"], data["model"]
    q = np.concatenate([data["queries"], [[np.nan, 0.2], [0.1, np.nan]]])  # NaN: missing_go_to_left's side
    expected = model.apply(q)
    out = jax.jit(tk.leaves)(forest, q)
    assert out.shape == (len(q), M) and out.dtype == jnp.int32
    np.testing.assert_array_equal(out, expected)
    np.testing.assert_array_equal(data["ops"]["lx"], model.apply(data["x"]))
    with float64():  # float64 queries are cast to float32, as sklearn does
        np.testing.assert_array_equal(tk.leaves(forest, jnp.asarray(q, jnp.float64)), expected)
    monkeypatch.setattr(tk, "_SELECT_MAX_D", 1)  # the gather that reads x_q[feature] for d > 8
    np.testing.assert_array_equal(jax.jit(lambda f, x: tk.leaves(f, x))(forest, q), expected)  # a fresh trace


def test_a_threshold_between_adjacent_float32s_splits_as_in_sklearn():
    """A float64 threshold just below float32 b: rounded to nearest it is b, and b would go left."""
    a = np.float32(4.0) + np.float32(2**-21)  # odd last bit: the midpoint rounds (to even) up to b
    b = np.nextafter(a, np.float32(8))
    x = np.array([[a], [b]], np.float64)
    model = tk.regressor(n_trees=1, n_min=2, seed=0).fit(x, np.array([0.0, 1.0]))
    tree = model.estimators_[0].tree_
    assert tree.node_count == 3  # (sklearn treats a feature range below 1e-7 as constant: not near 1.0)
    tree.threshold[0] = (np.float64(a) + np.float64(b)) / 2  # what a midpoint splitter would store
    assert np.float32(tree.threshold[0]) == b  # round-to-nearest goes wrong here
    expected = model.apply(x)
    assert expected[0, 0] != expected[1, 0]
    np.testing.assert_array_equal(tk.leaves(tk.export_forest(model, 4), x), expected)


def test_kernel_is_sklearns_same_leaf_fraction_symmetric_psd_with_unit_diagonal(data):
    w, a = data["ops"]["w_xx"], data["model"].apply(data["x"])
    np.testing.assert_allclose(w, (a[:, None, :] == a[None, :, :]).mean(axis=2), rtol=0, atol=1e-7)
    np.testing.assert_array_equal(w, w.T)
    np.testing.assert_array_equal(np.diag(w), 1.0)
    assert np.linalg.eigvalsh(w.astype(np.float64)).min() > -1e-5  # W = (1/M) Σ_k B_k B_kᵀ
    valid = data["valid"]
    assert 0.0 < w[valid][:, valid].mean() < 0.5  # the trees do separate the states


def test_weighted_sums_and_row_sums_equal_the_dense_products(data):
    ops, valid = data["ops"], data["valid"]
    w = ops["w_qx"].astype(np.float64)
    dense = w @ (valid[:, None] * data["cols"].astype(np.float64))
    assert ops["sums"].shape == dense.shape == (len(data["queries"]), data["cols"].shape[1])
    np.testing.assert_allclose(ops["sums"], dense, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(ops["rho"], w @ valid, rtol=1e-6)
    assert np.all(ops["rho"][:N][valid] >= 1.0)  # a valid sample shares every leaf with itself
    for per_step in (3, M):  # blocks of trees per segment-sum; M: one segment-sum over all trees
        ws = jax.jit(partial(tk.weighted_sums, node_capacity=CAP, trees_per_step=per_step))
        np.testing.assert_allclose(ws(ops["lq"], ops["lx"], valid, data["cols"]), dense, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("case", ["constant_y", "n_min_above_n_valid", "one_valid_row", "no_valid_row"])
def test_a_single_leaf_tree_gives_an_all_ones_kernel(data, case):
    x, y, valid, n_min = data["x"], data["y"], data["valid"], N_MIN
    if case == "constant_y":
        y = np.full(N, 2.5)
    elif case == "n_min_above_n_valid":
        n_min = int(valid.sum()) + 1
    elif case == "one_valid_row":
        valid = np.arange(N) == 5
    else:
        valid = np.zeros(N, bool)
    forest = tk.fit_forest(x, y, valid, n_trees=1, n_min=n_min, seed=0, node_capacity=CAP)
    np.testing.assert_array_equal(forest.n_nodes, [1])
    ops = _ops(forest, data["queries"], x, valid, data["cols"])
    np.testing.assert_array_equal(ops["lq"], 0)
    np.testing.assert_array_equal(ops["w_qx"], 1.0)
    np.testing.assert_allclose(ops["rho"], valid.sum())


def test_vmap_over_stacked_forests_equals_a_loop_and_refits_reuse_one_program(data):
    x, y, valid, q, cols = data["x"], data["y"], data["valid"], data["queries"], data["cols"]
    other = tk.fit_forest(x, -y, valid, n_trees=M, n_min=5, seed=7, node_capacity=CAP)
    assert not np.array_equal(other.n_nodes, data["forest"].n_nodes)  # trees of other sizes
    stacked = jax.tree.map(lambda *a: jnp.stack(a), data["forest"], other)
    out = jax.vmap(_ops, (0, None, None, None, None))(stacked, q, x, valid, cols)
    compiled = _ops._cache_size()
    loop = [data["ops"], _ops(other, q, x, valid, cols)]
    assert _ops._cache_size() == compiled  # a refit (trees of other sizes) is new data, not a new program
    for i, ops in enumerate(loop):
        for name, value in ops.items():
            np.testing.assert_array_equal(out[name][i], value, err_msg=name)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n_min": 1}, r"n_min=1 must be an integer ≥ 2"),
        ({"n_trees": 0}, r"n_trees=0 must be an integer ≥ 1"),
        ({"max_features": 20}, r"max_features=20 .* \[1, d=2\]"),
        ({"seed": -1}, r"seed=-1 must be an integer ≥ 0"),
        ({"node_capacity": 8}, r"node_capacity=8 is smaller than tree 0's \d+ nodes; allowed: ≥ \d+"),
        ({"x": np.zeros(N)}, r"x.shape=\(120,\) must be \(N, d\)"),
        ({"y": np.zeros(N + 1)}, r"y.shape=\(121,\) must be \(N,\) = \(120,\)"),
        ({"valid": np.ones(N)}, r"valid .*dtype float64.* must be a bool array of shape \(120,\)"),
        ({"y": np.full(N, np.nan)}, r"y must be finite in the valid rows"),
    ],
)
def test_bad_fit_input_is_a_value_error_naming_it(data, kwargs, match):
    args = {"x": data["x"], "y": data["y"], "valid": data["valid"]}
    opts = {"n_trees": 2, "n_min": N_MIN, "seed": 0, "node_capacity": CAP}
    for key, value in kwargs.items():
        (args if key in args else opts)[key] = value
    with pytest.raises(ValueError, match=match):
        tk.fit_forest(args["x"], args["y"], args["valid"], **opts)


def test_bad_operator_input_is_a_value_error_naming_it(data):
    forest, x, lx = data["forest"], data["x"], data["ops"]["lx"]
    valid = jnp.asarray(data["valid"])
    with pytest.raises(ValueError, match=r"x.shape=\(120,\) must be \(Q, d\)"):
        tk.leaves(forest, x[:, 0])
    with pytest.raises(ValueError, match=r"x.shape=\(120, 1\): the forest splits on feature 1"):
        tk.leaves(forest, x[:, :1])
    with pytest.raises(ValueError, match=r"query_leaves.shape=\(120, 5\), data_leaves.shape=\(120, 6\)"):
        tk.kernel_matrix(lx[:, :5], lx)
    with pytest.raises(ValueError, match=r"valid.shape=\(119,\) must be \(N,\) = \(120,\)"):
        tk.weighted_sums(lx, lx, valid[:-1], jnp.ones((N, 1)), CAP)
    with pytest.raises(ValueError, match=r"y.shape=\(120,\) must be \(N, c\)"):
        tk.weighted_sums(lx, lx, valid, jnp.ones(N), CAP)
    with pytest.raises(ValueError, match=r"node_capacity=0 must be an integer ≥ 1"):
        tk.weighted_sums(lx, lx, valid, jnp.ones((N, 1)), 0)
    with pytest.raises(ValueError, match=r"trees_per_step=4 must divide the number of trees M = 6"):
        tk.weighted_sums(lx, lx, valid, jnp.ones((N, 1)), CAP, trees_per_step=4)
