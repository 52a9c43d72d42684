"""The Extra-Trees kernel of the tree-based LAWER (thesis Ch. 7 §7.4.1, Eq. 7.5).

Notation (N samples in a fixed buffer, of which the ``valid`` rows are the data set; Q queries;
an ensemble of M trees T_k, each padded to C = ``node_capacity`` nodes):

  s_j ∈ R^d, V_j        states and the current value estimates the trees regress (s_j ↦ V_j)
  λ_k(s) ∈ {0, …, C−1}   the leaf of T_k that s falls in (:func:`leaves`; sklearn's ``apply``)
  w(s, s_j) = (1/M) Σ_k [λ_k(s) = λ_k(s_j)]                  the kernel (thesis Eq. 7.5, isSameLeaf)
  (W y)(s)  = Σ_j w(s, s_j) v_j y_j,  v_j ∈ {0, 1} valid      the kernel product (:func:`weighted_sums`)
  ρ(s)      = Σ_j w(s, s_j) v_j                               the local density (:func:`row_sums`)

Properties: w(s, s) = 1; w is symmetric on the data; each tree's term is the indicator of one
cell of a partition, so W = (1/M) Σ_k E_k E_kᵀ (E_k the N × C leaf membership of tree k) is
positive semi-definite. W y never forms the N × N matrix: per tree the leaf sums
S_k(c) = Σ_{j: λ_k(s_j) = c} v_j y_j are a ``segment_sum``, and (W y)(s) = (1/M) Σ_k S_k(λ_k(s))
is a gather — O((N + Q) M c) for c columns. B trees share one ``segment_sum`` (their ids offset
by b C, b < B) and a ``lax.scan`` runs over the M / B blocks; B = M is one call for all trees.
The LAWER fits read it through :func:`mpjax.value.lawer_kernels.moment_columns` and
:func:`~mpjax.value.lawer_kernels.solve_moments`::

    m = weighted_sums(leaves(forest, xq), leaves(forest, x), valid, moment_columns(x, y, u), C)
    prediction, weight = solve_moments(m, xq, k, ridge, form)

Host side and device side: the trees are grown by scikit-learn's ``ExtraTreesRegressor`` on
the host (:func:`fit_forest`; it is a classic that a well-kept library implements — DESIGN
rule 9) and exported into padded arrays of one fixed capacity C (:class:`Forest`, a pytree),
so that everything after the fit — traversal, kernel products — is pure JAX, jittable,
vmappable over stacked forests, and one refit with trees of another size reuses the compiled
program. A leaf of every tree holds at least one valid sample, so a tree has at most
2 N_valid − 1 nodes and C = 2 N_buffer always suffices.

**Chosen** (the thesis leaves these open, spec Ch. 7 ambiguities 7):

* n_min. The thesis calls n_min "the maximum number of samples per leaf"; Ernst et al. (2005),
  whom it cites, define n_min as the minimum sample size for splitting a node, which is
  sklearn's ``min_samples_split``: a node with ≥ n_min samples is split (unless its inputs or
  its targets are constant), so leaves hold < n_min samples (≤ n_min − 1). The literal
  reading (≤ n_min per leaf) would be ``min_samples_split = n_min + 1``; the two differ by one
  sample per leaf. We pass ``min_samples_split = n_min`` (Ernst's definition); sklearn needs
  n_min ≥ 2. Thesis values: 1-link swing-up n_min = 7, M = 80, K = 20; 2-link tasks n_min = 8.
* K. Geurts et al. (2006) draw K distinct attributes per node among the non-constant ones,
  one uniform random cut each, and keep the best by variance reduction; K ≥ d therefore means
  "all attributes, one cut each". The thesis' K = 20 exceeds the state dimension (2–4), and
  sklearn's ``max_features`` cannot exceed d either (it draws distinct features; several
  random cuts per feature cannot be expressed), so K > d is read as all d features:
  ``max_features=None`` (the default). An integer K ≤ d is passed through.
* Edge cases: a constant target (or constant states) gives sklearn single-leaf trees, so the
  kernel is all ones — every sample is equally similar; fewer valid rows than n_min also give
  one leaf; zero valid rows give a forest of single-leaf trees without calling sklearn.
* Comparison. sklearn casts X to float32 and sends a sample left when
  ``float64(x_f) <= threshold`` (threshold stored in float64). A float32 comparison with the
  threshold rounded to nearest can disagree: a threshold just below a float32 value x rounds
  up to x, and x then goes left in float32 but right in sklearn (likely for thresholds that
  are midpoints of adjacent float32 values). We store each threshold rounded *down* to the
  largest float32 t₃₂ ≤ t: for every float32 x, x ≤ t₃₂ ⇔ x ≤ t, so :func:`leaves` casts the
  queries to float32 (as sklearn does, under x64 too) and agrees with ``apply`` exactly. A NaN
  query goes to the side sklearn sends it (``missing_go_to_left``: the larger child when the
  training data had no missing value); ±inf go right / left (sklearn rejects them).
* Seeds. sklearn needs an integer ``random_state``; a learner that keeps a JAX key derives
  one per refit on the host (e.g. ``int(jax.random.randint(key, (), 0, 2**31 - 1))``).

References: G. Neumann, PhD thesis (TU Graz 2012), Ch. 7 §7.4.1 (Eq. 7.5) and §7.5 (the
settings); D. Ernst, P. Geurts, L. Wehenkel, "Tree-based batch mode reinforcement learning",
JMLR 6 (2005); P. Geurts, D. Ernst, L. Wehenkel, "Extremely randomized trees", Machine
Learning 63 (2006).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from mpjax._checks import check_int, concrete
from mpjax._struct import pytree_dataclass

if TYPE_CHECKING:
    from sklearn.ensemble import ExtraTreesRegressor

__all__ = [
    "Forest",
    "export_forest",
    "fit_forest",
    "kernel_matrix",
    "leaves",
    "regressor",
    "row_sums",
    "single_leaf_forest",
    "weighted_sums",
]

_LEAF = -1  # sklearn's TREE_LEAF: children_left == children_right == -1 at a leaf
_SELECT_MAX_D = 8  # leaves reads x_q[feature] by d selects up to this d, by a gather beyond


@pytree_dataclass
class Forest:
    """An Extra-Trees ensemble as padded arrays (module notation); shapes for M trees of capacity C.

    Stack forests along a new leading axis (``jax.tree.map(lambda *a: jnp.stack(a), *forests)``)
    to vmap :func:`leaves` over them; all fields then gain that axis.

    Attributes:
      left: (M, C) int32, the child of the ``x[feature] <= threshold`` branch; −1 at leaves and
        in the padding past a tree's nodes.
      right: (M, C) int32, the other child; −1 at leaves and padding.
      feature: (M, C) int32, the split feature (0 at leaves and padding, never read there).
      threshold: (M, C) float32, the split threshold rounded down to float32 (module docstring).
      missing_left: (M, C) bool, where a NaN feature value goes (sklearn's ``missing_go_to_left``).
      n_nodes: (M,) int32, the nodes each tree uses (≤ C); its leaf count is (n_nodes + 1) / 2.
    """

    left: jax.Array
    right: jax.Array
    feature: jax.Array
    threshold: jax.Array
    missing_left: jax.Array
    n_nodes: jax.Array

    @property
    def n_trees(self) -> int:
        """M (the last-but-one axis of the node arrays)."""
        return int(self.left.shape[-2])

    @property
    def node_capacity(self) -> int:
        """C (the last axis of the node arrays): a static size, also under jit and vmap."""
        return int(self.left.shape[-1])


# ---------------------------------------------------------------------------------------------
# Host side: fitting and export


def _round_down_f32(t: np.ndarray) -> np.ndarray:
    """The largest float32 ≤ t, elementwise: for float32 x, x ≤ result ⇔ x ≤ t (t (…) float64 finite)."""
    t = np.asarray(t, np.float64)
    t32 = t.astype(np.float32)
    up = t32.astype(np.float64) > t
    return np.where(up, np.nextafter(t32, np.float32(-np.inf)), t32).astype(np.float32)


def _check_max_features(max_features: Any, n_features: int | None) -> None:
    if max_features is None:
        return
    check_int("max_features", max_features, 1)
    if n_features is not None and max_features > n_features:
        raise ValueError(
            f"max_features={max_features!r} must be None (all features) or an integer in [1, d={n_features}]: "
            "sklearn draws distinct features per node, so K > d (the thesis' K = 20) is max_features=None"
        )


def regressor(
    *, n_trees: int, n_min: int, max_features: int | None = None, seed: int, n_jobs: int | None = None
) -> ExtraTreesRegressor:
    """The unfitted ``ExtraTreesRegressor`` of the thesis' kernel (module docstring, **Chosen**).

    Args:
      n_trees: M ≥ 1.
      n_min: ≥ 2, sklearn's ``min_samples_split`` (a node with ≥ n_min samples is split).
      max_features: K ≤ d, or None for all d features (the thesis' K = 20 > d).
      seed: the ``random_state``, an integer in [0, 2³²).
      n_jobs: sklearn's ``n_jobs`` (threads growing the trees; the trees do not depend on it).

    Returns:
      ``ExtraTreesRegressor(n_estimators=n_trees, min_samples_split=n_min, max_features=max_features,
      bootstrap=False, random_state=seed, n_jobs=n_jobs)``.
    """
    from sklearn.ensemble import ExtraTreesRegressor  # host side only: importing sklearn costs ~1 s

    check_int("n_trees", n_trees, 1)
    check_int("n_min", n_min, 2)
    _check_max_features(max_features, None)
    check_int("seed", seed, 0)
    if seed >= 2**32:
        raise ValueError(f"seed={seed!r} must be an integer in [0, 2**32) (sklearn's random_state)")
    return ExtraTreesRegressor(
        n_estimators=int(n_trees),
        min_samples_split=int(n_min),
        max_features=None if max_features is None else int(max_features),
        bootstrap=False,
        random_state=int(seed),
        n_jobs=n_jobs,
    )


def single_leaf_forest(n_trees: int, node_capacity: int) -> Forest:
    """M trees that are one leaf each (every query lands in node 0; the kernel is all ones): a :class:`Forest`."""
    check_int("n_trees", n_trees, 1)
    check_int("node_capacity", node_capacity, 1)
    shape = (n_trees, node_capacity)
    return Forest(
        left=jnp.full(shape, _LEAF, jnp.int32),
        right=jnp.full(shape, _LEAF, jnp.int32),
        feature=jnp.zeros(shape, jnp.int32),
        threshold=jnp.zeros(shape, jnp.float32),
        missing_left=jnp.zeros(shape, bool),
        n_nodes=jnp.ones((n_trees,), jnp.int32),
    )


def export_forest(model: Any, node_capacity: int) -> Forest:
    """A fitted sklearn forest (or a list of fitted trees) as a :class:`Forest` of capacity C.

    Args:
      model: a fitted ``ExtraTreesRegressor`` (its ``estimators_``) or a sequence of fitted
        sklearn decision trees.
      node_capacity: C ≥ 1, the padded node count; static (one compiled program per C).

    Returns:
      The :class:`Forest`, M = the number of trees.

    Raises:
      ValueError: a tree has more than C nodes.
    """
    check_int("node_capacity", node_capacity, 1)
    estimators = getattr(model, "estimators_", None)
    if estimators is None and not isinstance(model, list | tuple):
        raise ValueError(f"model={type(model).__name__} must be a fitted sklearn forest or a sequence of fitted trees")
    trees: list[Any] = [getattr(est, "tree_", None) for est in (model if estimators is None else estimators)]
    if not trees or any(tree is None for tree in trees):
        raise ValueError("model must hold at least one tree, each fitted (with a tree_)")
    shape = (len(trees), node_capacity)
    left = np.full(shape, _LEAF, np.int32)
    right = np.full(shape, _LEAF, np.int32)
    feature = np.zeros(shape, np.int32)
    threshold = np.zeros(shape, np.float32)
    missing_left = np.zeros(shape, bool)
    n_nodes = np.zeros(len(trees), np.int32)
    for k, tree in enumerate(trees):
        n = int(tree.node_count)
        if n > node_capacity:
            raise ValueError(
                f"node_capacity={node_capacity!r} is smaller than tree {k}'s {n} nodes; allowed: "
                f"≥ {n} (2 × the data buffer size always suffices: each leaf holds ≥ 1 sample)"
            )
        split = np.asarray(tree.children_left) != _LEAF
        left[k, :n] = tree.children_left
        right[k, :n] = tree.children_right
        feature[k, :n] = np.where(split, tree.feature, 0)
        threshold[k, :n] = np.where(split, _round_down_f32(np.where(split, tree.threshold, 0.0)), 0.0)
        missing_left[k, :n] = np.asarray(tree.missing_go_to_left).astype(bool) & split
        n_nodes[k] = n
    return Forest(
        left=jnp.asarray(left),
        right=jnp.asarray(right),
        feature=jnp.asarray(feature),
        threshold=jnp.asarray(threshold),
        missing_left=jnp.asarray(missing_left),
        n_nodes=jnp.asarray(n_nodes),
    )


def fit_forest(
    x: Any,
    y: Any,
    valid: Any,
    *,
    n_trees: int,
    n_min: int,
    max_features: int | None = None,
    seed: int,
    node_capacity: int,
    n_jobs: int | None = None,
) -> Forest:
    """Grow the Extra-Trees s_j ↦ V_j on the valid rows (host side) and export them (thesis §7.4.1).

    Args:
      x: (N, d) states (NumPy or JAX; finite in the valid rows).
      y: (N,) the current value estimates V_j (finite in the valid rows).
      valid: (N,) bool, the rows of the data set.
      n_trees: M ≥ 1 (thesis: 80).
      n_min: ≥ 2, the minimum sample count of a node that is split (thesis: 7 for the 1-link,
        8 for the 2-link tasks; module docstring).
      max_features: K ≤ d, or None for all d features (the thesis' K = 20 > d; module docstring).
      seed: sklearn's ``random_state``, an integer in [0, 2³²).
      node_capacity: C, the padded node count (static; 2 N always suffices).
      n_jobs: sklearn's ``n_jobs`` (threads; the trees do not depend on it). None: one thread, which was
        faster than -1 on 2 CPU cores (M = 80, N ≤ 2000).

    Returns:
      The :class:`Forest` (M trees of capacity C); single-leaf trees when no row is valid.

    Raises:
      ValueError: bad sizes or shapes, non-finite valid rows, or a tree larger than C.
    """
    x = np.asarray(x)
    y = np.asarray(y)
    valid = np.asarray(valid)
    if x.ndim != 2 or x.shape[1] < 1:
        raise ValueError(f"x.shape={x.shape} must be (N, d) with d ≥ 1")
    n, d = x.shape
    if y.shape != (n,):
        raise ValueError(f"y.shape={y.shape} must be (N,) = ({n},), one value per row of x")
    if valid.shape != (n,) or valid.dtype != np.bool_:
        raise ValueError(f"valid (shape {valid.shape}, dtype {valid.dtype}) must be a bool array of shape ({n},)")
    _check_max_features(max_features, d)
    model = regressor(n_trees=n_trees, n_min=n_min, max_features=max_features, seed=seed, n_jobs=n_jobs)
    check_int("node_capacity", node_capacity, 1)
    xv = x[valid].astype(np.float64)
    yv = y[valid].astype(np.float64)
    if not np.all(np.isfinite(xv)):
        raise ValueError("x must be finite in the valid rows (non-finite states found)")
    if not np.all(np.isfinite(yv)):
        raise ValueError("y must be finite in the valid rows (non-finite values found)")
    if len(yv) == 0:  # sklearn cannot fit on no samples; one leaf per tree is what it would grow
        return single_leaf_forest(n_trees, node_capacity)
    return export_forest(model.fit(xv, yv), node_capacity)


# ---------------------------------------------------------------------------------------------
# Device side: traversal and kernel operators


def leaves(forest: Forest, x: jax.Array) -> jax.Array:
    """The leaf λ_k(x_q) of every tree for every query, equal to sklearn's ``apply`` (pure JAX).

    All (tree, query) pairs descend together, one level per ``lax.while_loop`` step, until
    every pair sits at a leaf (``left == −1``); the loop runs (max depth) steps of O(M Q) work,
    one gather of a packed node row each (left, right, feature, threshold bits, NaN side). Queries are cast
    to float32 and compared with the rounded-down thresholds (module docstring), so the result
    is sklearn's exactly, for any input dtype and under x64 too.

    Args:
      forest: the :class:`Forest` (M trees of capacity C).
      x: (Q, d) queries; d must cover every split feature of the forest.

    Returns:
      (Q, M) int32 node indices in [0, C) (leaves of each tree).
    """
    x = jnp.asarray(x)
    if x.ndim != 2:
        raise ValueError(f"x.shape={x.shape} must be (Q, d)")
    if forest.left.ndim != 2:
        raise ValueError(f"forest.left.shape={forest.left.shape} must be (M, C); vmap over stacked forests")
    feat = concrete(forest.feature)
    if feat is not None and feat.size and int(feat.max()) >= x.shape[1]:
        raise ValueError(f"x.shape={x.shape}: the forest splits on feature {int(feat.max())}, so d must be > that")
    m, cap = forest.left.shape
    q, d = x.shape
    xt = x.astype(jnp.float32).T  # (d, Q)
    # one packed row per node (node c of tree k at row k C + c): one gather per level, not five
    table = jnp.stack(
        [
            forest.left,
            forest.right,
            forest.feature,
            lax.bitcast_convert_type(forest.threshold.astype(jnp.float32), jnp.int32),
            forest.missing_left.astype(jnp.int32),
        ],
        axis=-1,
    ).reshape(m * cap, 5)
    base = (jnp.arange(m, dtype=jnp.int32) * cap)[:, None]  # (M, 1): tree-major pairs (M, Q)

    def feature_values(f: jax.Array) -> jax.Array:
        """x_q[f_kq]: (M, Q). For few features d selects beat a gather (measured ~1.3x at d = 3)."""
        if d > _SELECT_MAX_D:
            return xt[f, jnp.arange(q)[None, :]]
        v = jnp.broadcast_to(xt[0][None, :], f.shape)
        for i in range(1, d):
            v = jnp.where(f == i, xt[i][None, :], v)
        return v

    def cond(carry: tuple[jax.Array, jax.Array]) -> jax.Array:
        return jnp.any(carry[1][..., 0] != _LEAF)

    def body(carry: tuple[jax.Array, jax.Array]) -> tuple[jax.Array, jax.Array]:
        node, row = carry  # (M, Q) nodes and their (M, Q, 5) table rows
        left, right, thr = row[..., 0], row[..., 1], lax.bitcast_convert_type(row[..., 3], jnp.float32)
        v = feature_values(row[..., 2])
        go_left = (v <= thr) | (jnp.isnan(v) & (row[..., 4] != 0))  # sklearn's apply (_tree.pyx)
        nxt = jnp.where(left == _LEAF, node, jnp.where(go_left, left, right))
        return nxt, table[base + nxt]

    node0 = jnp.zeros((m, q), jnp.int32)
    node, _ = lax.while_loop(cond, body, (node0, jnp.broadcast_to(table[base], (m, q, 5))))
    return node.T


def _check_leaves(query_leaves: jax.Array, data_leaves: jax.Array) -> tuple[int, int, int]:
    if query_leaves.ndim != 2 or data_leaves.ndim != 2 or query_leaves.shape[1] != data_leaves.shape[1]:
        raise ValueError(
            f"query_leaves.shape={query_leaves.shape}, data_leaves.shape={data_leaves.shape} must be (Q, M) and (N, M)"
        )
    return query_leaves.shape[0], data_leaves.shape[0], query_leaves.shape[1]


def weighted_sums(
    query_leaves: jax.Array,
    data_leaves: jax.Array,
    valid: jax.Array,
    y: jax.Array,
    node_capacity: int,
    trees_per_step: int = 1,
) -> jax.Array:
    """(W y)(s_q) = Σ_j w(s_q, s_j) v_j y_j (thesis Eq. 7.5) without the Q × N kernel.

    The leaf sums S_k(c) = Σ_{j: λ_k(s_j) = c} v_j y_j of B trees at a time are one
    ``segment_sum`` over the ids b C + λ_k(s_j) (b < B the tree's place in the block), gathered
    at the query leaves and summed; a ``lax.scan`` runs over the M / B blocks and the result is
    the mean over the trees. O((N + Q) M c) time, O(B C c + Q B c) memory; no Q × N array.

    ``trees_per_step`` B: 1 (the default) keeps each tree's (C, c) table in the CPU's cache —
    measured 5x faster than B = M on 2 CPU cores at N = 2000, Q = 4000, M = 80, c = 14, whose
    (M C, c) table is 18 MB; B = M is one segment-sum over all trees (no sequential steps; for
    accelerators).

    Args:
      query_leaves: (Q, M) int32 leaves of the queries (:func:`leaves`).
      data_leaves: (N, M) int32 leaves of the data.
      valid: (N,) bool, the rows that count.
      y: (N, c) columns to sum (e.g. :func:`~mpjax.value.lawer_kernels.moment_columns`).
      node_capacity: C of the forest (static: ``forest.node_capacity``).
      trees_per_step: B, a divisor of M (static).

    Returns:
      (Q, c) in y's dtype.
    """
    q, n, m = _check_leaves(query_leaves, data_leaves)
    check_int("node_capacity", node_capacity, 1)
    check_int("trees_per_step", trees_per_step, 1)
    if m % trees_per_step:
        raise ValueError(f"trees_per_step={trees_per_step!r} must divide the number of trees M = {m}")
    if valid.shape != (n,):
        raise ValueError(f"valid.shape={valid.shape} must be (N,) = ({n},)")
    if y.ndim != 2 or y.shape[0] != n:
        raise ValueError(f"y.shape={y.shape} must be (N, c) with N = {n}")
    b, c = trees_per_step, y.shape[1]
    steps = m // b
    base = (jnp.arange(b, dtype=jnp.int32) * node_capacity)[None, :]  # (1, B): a block's trees side by side
    vy = jnp.where(valid[:, None], y, jnp.zeros((), y.dtype))  # (N, c)
    rows = jnp.broadcast_to(vy[:, None, :], (n, b, c)).reshape(n * b, c)  # row j B + t: v_j y_j

    def block(acc: jax.Array, leaves_b: tuple[jax.Array, jax.Array]) -> tuple[jax.Array, None]:
        lq, lx = leaves_b  # (Q, B), (N, B)
        sums = jax.ops.segment_sum(rows, (lx + base).reshape(-1), num_segments=b * node_capacity)  # (B C, c)
        return acc + jnp.sum(sums[lq + base], axis=1), None

    def by_block(leaves_: jax.Array) -> jax.Array:  # (R, M) -> (M / B, R, B)
        return leaves_.T.reshape(steps, b, leaves_.shape[0]).transpose(0, 2, 1)

    acc0 = jnp.zeros((q, c), y.dtype)
    if steps == 1:  # B = M: one segment-sum over all trees, no loop
        acc, _ = block(acc0, (query_leaves, data_leaves))
    else:
        acc, _ = lax.scan(block, acc0, (by_block(query_leaves), by_block(data_leaves)))
    return acc / m  # thesis Eq. 7.5: the mean over the trees


def row_sums(
    query_leaves: jax.Array, data_leaves: jax.Array, valid: jax.Array, node_capacity: int, trees_per_step: int = 1
) -> jax.Array:
    """ρ(s_q) = Σ_j w(s_q, s_j) v_j, the local density (≥ 1 at a valid data point): (Q,) float32.

    Args:
      query_leaves: (Q, M) int32; data_leaves: (N, M) int32; valid: (N,) bool;
      node_capacity: C (static); trees_per_step: as in :func:`weighted_sums`.
    """
    ones = jnp.ones((data_leaves.shape[0], 1), jnp.float32)
    return weighted_sums(query_leaves, data_leaves, valid, ones, node_capacity, trees_per_step)[:, 0]


def kernel_matrix(query_leaves: jax.Array, data_leaves: jax.Array, dtype: Any = jnp.float32) -> jax.Array:
    """The dense kernel w(s_q, s_j) (thesis Eq. 7.5) by leaf comparison, O(Q N M) time, O(Q N) memory.

    Args:
      query_leaves: (Q, M) int32 leaves of the queries.
      data_leaves: (N, M) int32 leaves of the data.
      dtype: the result's floating dtype.

    Returns:
      (Q, N) ``dtype``, the fraction of trees in which query q and sample j share a leaf.
    """
    _, _, m = _check_leaves(query_leaves, data_leaves)

    def add_tree(count: jax.Array, leaves_k: tuple[jax.Array, jax.Array]) -> tuple[jax.Array, None]:
        lq, ld = leaves_k
        return count + (lq[:, None] == ld[None, :]).astype(jnp.int32), None

    count0 = jnp.zeros((query_leaves.shape[0], data_leaves.shape[0]), jnp.int32)
    count, _ = lax.scan(add_tree, count0, (query_leaves.T, data_leaves.T))  # O(Q N) memory, not O(Q N M)
    return count.astype(dtype) / m
