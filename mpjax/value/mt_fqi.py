r"""Motion-template RL: SMDP fitted Q-iteration over a library of templates with optimized LAWER
(thesis Ch. 7, §7.2–7.7), with Gaussian or Extra-Trees kernels.

Notation (P templates m_p of a :class:`~mpjax.primitives.motion_templates.TemplateLibrary`, a
buffer H_p of capacity N per template; ds = O + A the extended state [observation, last
torque u_t]; W the padded parameter size; k = 0 … L−1 the FQI iteration):

  H_p = {⟨s_i, w_i, r_i, d_i, s'_i, e_i⟩}      executions of m_p: start state, parameters,
                                                discounted reward, duration (s), successor,
                                                e_i = the episode ended with it
  x_i = √D_p (s_i − s̄_p)                        coordinates of template p (D_p its metric)
  w_ij = exp(−|x_i − x_j|²)                     Gaussian kernel (thesis §7.3)
  w_ij = (1/M) Σ_k isSameLeaf(T_k, s_i, s_j)    Extra-Trees kernel (Eq. 7.5; value/tree_kernels.py)
  ρ_i = Σ_j w_ij                                 local density
  V_q(s) = β₀ of the local linear fit in [1, x − x_s] of Q̃^q with weights w_j(s) u^q_j,
           ≤ max_{j: w_j(s) > 0.001} Q̃^q_j       (thesis §7.3, the Ch. 4 bound)
  Q̃^p_{k+1}(i) = r_i + e^{−β d_i} (1 − e_i) max_{q ∈ A(p)} V^q_k(s'_i)    SMDP targets (Eq. 7.4, §7.4)
  C(u) = (1/Z) Σ_j u_j (Q_j − V_j) − λ Σ_i (Σ_j w_ij u_j − η)² / ρ_i,  Z = (1/N) Σ_i |Q_i|   (Eq. 7.8)
  ∂C/∂u_k = (1/Z)(Q_k − V_k) − 2λ Σ_i w_ik (Σ_j w_ij u_j − η)/ρ_i                           (Eq. 7.9)
  u ← clip(u + (0.01 / max_k |∂C/∂u_k|) ∂C/∂u, 0, 1)                                      (§7.6)
  π(m_p | s) ∝ exp(V_p(s)/T) over p ∈ A(σ)      soft-max template selection (§7.1)
  π_p(w | s) = N(μ_p(s), Σ_p(s))                parameter policy (§7.7)
  μ_p(s) = (S μ̂(s) + α_μ μ⁰_p)/(S + α_μ),  μ̂ the local linear fit of the w_j with weights
           w_j(s) u_j, S = Σ_j w_j(s) u_j
  Σ_p(s) = (α₀ diag(σ⁰_p)² + Σ_j w_j(s) u^exp_j (w_j − μ_p(s_j))(w_j − μ_p(s_j))ᵀ)/(α₀ + Σ_j w_j(s) u^exp_j)

Optimized LAWER (§7.6) replaces LAWER's u_i = exp(τĀ_i): the weights u solve max C(u), a
trade-off between greediness (the advantage term) and a summed activation Σ_j w_ij u_j ≈ η
at every state (the constraint of Eq. 7.7, softened with weight λ). N_opt gradient-ascent steps
with the largest change of any u_i exactly 0.01, u clipped to [0, 1]; V(s_i) (and, with the
tree kernel, the trees and w_ij) re-estimated every M_opt steps. A second set u^exp comes from
the same optimisation with η = η_exp: "always the best η_exp locally neighboured actions" set
the exploration covariance.

Structure
---------
* One buffer per template, stacked: :class:`~mpjax.value.fqi.Transitions` with a leading P
  axis (capacity N each, ``valid`` masks), so every per-template computation is ``vmap`` over
  P and one FQI iteration over all templates is one compiled call.
* **Gaussian kernel**: the N × N data kernels are computed once per :func:`fit` (the data do
  not change during FQI); the whole fit — L iterations, each with the cross-template targets
  and N_opt optimisation steps — is one jitted program (``lax.scan`` over iterations,
  ``lax.fori_loop`` over steps); :func:`fit` compiles once per (config, library, capacity).
* **Tree kernel**: the trees are fit by scikit-learn on the host (:mod:`mpjax.value.tree_kernels`)
  every M_opt steps; everything else (leaf indices by traversal of the exported trees, the
  kernel products as segment sums, the steps) runs jitted between two refits. The fit is a host
  loop of N_opt/M_opt refits per FQI iteration.
* :class:`Chooser` is the executor's ``choose`` (:mod:`mpjax.primitives.smdp`): template by
  soft-max over V_p, parameters from π_p; the model is its (traced) parameter, so collecting
  data with a new model does not recompile. :func:`collect` runs B episodes through the one
  rollout engine and :func:`add_episodes` appends their template executions to the buffers.

**Chosen** where the texts are silent (spec part 3 §5 A3–A7; the experiments document theirs):

* r_i is the discounted within-template sum Σ_j e^{−β j Δt} r_j on the control grid (the
  executor's ``discounted_reward``; the task's terminal reward enters discounted by e^{−β d}).
* Q(s_j, a_j) in Eq. 7.8 is the target Q̃_j itself: the Ch. 7 tasks are deterministic, so Q̃_j =
  r_j + e^{−β d_j} V(s'_j) is the exact Q of the executed sample under the current V, and an LWR
  Q over [s, w_p] would need an action bandwidth that the texts do not give for 3–11 parameters.
* Initial u: at the first FQI iteration of a :func:`fit`, u = clip(η/ρ, 0, 1) (each state's
  activation starts near η); later iterations warm-start from the previous iteration's u.
  V is re-estimated at steps 0, M_opt, 2M_opt, … and once after the last step. V_0 = 0.
* Z is floored at the smallest normal float (all-zero targets); the step is 0 where ∂C/∂u = 0.
* The bound V ≤ max nearby Q̃ is kept (the Ch. 4 rule §7.3 recaps); a template with no data has
  V ≡ 0 (optimistic: all Ch. 7 rewards are ≤ 0, so an untried template is tried). A non-finite
  target is replaced by the worst finite one and counted.
* Local fits: ridge relative to the summed weights on the slopes only, as :mod:`mpjax.value.lawer`
  (``ridge_form``), in the coordinates x (the Gaussian metric also scales the coordinates of the
  tree kernel's fits; a metric entry of 0 drops that state dimension from the template's kernel
  and fits, as for the u_t extension of templates that do not read it).
* Trees (tree kernel) are fit on the coordinates x; at the start of every :func:`fit` on the
  targets Q̃ of the first iteration (V_0 = 0 is constant and would give single-leaf trees),
  then on V(s_i) at every re-estimation.
* Parameter policy: the mean is blended with the initial mean μ⁰ by a prior weight α_μ
  (``mean_prior``; near data S ≈ η = 1 by construction of the constraint, far from data S → 0 and
  μ → μ⁰); the covariance is the u^exp-weighted covariance with the Ch. 4 prior α₀ σ⁰² (α₀ = 3),
  around μ(s_j) at the data. Samples are clipped to the template's parameter box; padded
  entries are 0.
* Template selection temperature T (``Params.temperature``): a parameter of the experiment.
* Executions cut by the horizon before their duration, other than terminal templates', are
  not stored (their reward covers part of the template only); executions with a non-finite
  reward or state are not stored either; both are counted (:func:`add_episodes`).
* A sample is terminal (no bootstrap) when the task's termination fired in it or when its
  template is terminal (m5 running to its end or to the episode's). A non-terminal template that
  completed its duration when the episode was cut (by the horizon or the executor's segment
  limit K) bootstraps from V(s'): the cut is artificial, and a terminal 0 there would reward
  ending the episode early (all rewards are ≤ 0).

References
----------
G. Neumann, W. Maass, J. Peters. Learning complex motions by sequencing simpler motion
templates. ICML 2009. G. Neumann, PhD thesis, TU Graz 2012, Ch. 7 (Eqs. 7.1–7.9, §7.7).
D. Ernst, P. Geurts, L. Wehenkel. Tree-based batch mode reinforcement learning. JMLR 6 (2005).
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import warnings
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jax.typing import ArrayLike, DTypeLike

from mpjax._checks import check_choice, check_float, check_int, check_nonnegative, check_positive
from mpjax._linalg import jittered_cholesky, map_chunks
from mpjax._struct import config_dataclass, pytree_dataclass
from mpjax.primitives import smdp
from mpjax.primitives.motion_templates import TemplateLibrary
from mpjax.regression.kernels import sq_dist_matrix
from mpjax.types import Key, Task
from mpjax.value import fqi, tree_kernels
from mpjax.value.fqi import Transitions
from mpjax.value.lawer_kernels import HIGHEST, moment_columns, solve_moments

__all__ = [
    "KERNELS",
    "ChooseParams",
    "Chooser",
    "Config",
    "Learner",
    "Model",
    "Params",
    "TemplateKernel",
    "activation_error",
    "add_episodes",
    "ascent_steps",
    "check_library",
    "collect",
    "cycle",
    "cycle_batch",
    "default_params",
    "empty_buffers",
    "empty_model",
    "fit",
    "init_learner",
    "objective",
    "objective_gradient",
    "optimize_weights",
    "policy",
    "template_kernel",
    "value_at",
    "values",
]

KERNELS = ("gauss", "tree")
# Tree-kernel fits at this many queries or fewer use the dense (Q, N) weights: the per-tree leaf
# tables of the segment sums cost O(M · node capacity · columns) whatever Q is.
_DENSE_TREE_QUERIES = 64


@config_dataclass
class Config:
    """Static sizes and switches.

    Attributes:
      capacity: N, rows of each template's buffer.
      n_fqi: L, FQI iterations per :func:`fit` (an episodic SMDP with at most K decisions needs
        K iterations to carry the final reward back to the first decision).
      n_opt: N_opt, optimized-LAWER gradient steps per FQI iteration (thesis: 1000).
      m_opt: M_opt, steps between re-estimations of V (and the trees) (thesis: 100); divides n_opt.
      kernel: ``"gauss"`` or ``"tree"``.
      n_trees: M, trees of the Extra-Trees kernel (thesis: 80).
      n_min: n_min of the trees (thesis: 7 for the 1-link, 8 for the 2-link tasks).
      step: the largest change of any u_i per step (thesis: 0.01).
      bound_threshold: kernel weight above which a sample's target bounds V (thesis: 0.001).
      ridge_form: ``"relative"`` or ``"absolute"`` (:func:`mpjax.value.lawer_kernels.add_ridge`).
      query_chunk: queries per block of the Gaussian cross-kernel products.
      n_jobs: scikit-learn's ``n_jobs`` for the tree fits (None: one core; −1: all cores).
      refit_threads: templates whose trees are refit side by side (host threads; 1: in turn).
        On a many-core host this beats ``n_jobs`` (80 trees on ~10³ samples are too small a job
        to split over cores).
      tree_dense_max: capacities up to which the tree kernel also stores its (N, N) data kernel
        (built once per refit by leaf comparison): the optimisation's two kernel products per
        step are then two matrix products instead of 2 M per-tree segment sums (on one H100 the
        M sequential segment sums of N_opt steps were most of a learning cycle; on 2 CPU cores
        N = 1024 steps are 2.9x faster). Above it (memory P N² floats) the segment sums.
    """

    capacity: int = 1024
    n_fqi: int = 12
    n_opt: int = 1000
    m_opt: int = 100
    kernel: str = "gauss"
    n_trees: int = 80
    n_min: int = 7
    step: float = 0.01
    bound_threshold: float = 1e-3
    ridge_form: str = "relative"
    query_chunk: int = 2048
    n_jobs: int | None = None
    refit_threads: int = 1
    tree_dense_max: int = 4096

    def __post_init__(self) -> None:
        for name in (
            "capacity",
            "n_fqi",
            "n_opt",
            "m_opt",
            "n_trees",
            "n_min",
            "query_chunk",
            "refit_threads",
            "tree_dense_max",
        ):
            check_int(f"mt_fqi.Config.{name}", getattr(self, name), 1)
        check_choice("mt_fqi.Config.kernel", self.kernel, KERNELS)
        check_choice("mt_fqi.Config.ridge_form", self.ridge_form, ("relative", "absolute"))
        check_float("mt_fqi.Config.step", self.step, 0.0, 1.0)
        check_float("mt_fqi.Config.bound_threshold", self.bound_threshold, 0.0, 1.0)
        if self.kernel == "tree" and 1.0 / self.n_trees <= self.bound_threshold:
            raise ValueError(
                f"mt_fqi.Config.n_trees={self.n_trees}: one shared leaf (weight 1/n_trees) must exceed "
                f"bound_threshold={self.bound_threshold} (the bound's neighbourhood is 'shares a leaf')"
            )
        if self.n_opt % self.m_opt:
            raise ValueError(f"mt_fqi.Config.m_opt={self.m_opt} must divide n_opt={self.n_opt}")

    @property
    def n_chunks(self) -> int:
        return self.n_opt // self.m_opt

    @property
    def node_capacity(self) -> int:
        """Nodes per exported tree: a binary tree on N samples has at most 2N − 1."""
        return 2 * self.capacity


@pytree_dataclass
class Params:
    """What one may sweep or vmap (float arrays; P templates, ds extended state, W parameters).

    Attributes:
      state_metric: (P, ds) diagonal of D_p (0 drops a dimension from template p's kernel).
      beta: () SMDP discount rate β (1/s) (thesis: 0.2).
      lam: () λ of Eq. 7.8 (thesis: 0.025).
      eta_exp: () η_exp of the exploration weights (thesis: 20 (1-link), 25 (2-link)).
      ridge: () ridge λ of the local fits.
      alpha0: () prior weight of the initial covariance (Ch. 4: 3).
      mean_prior: () α_μ, prior weight of the initial mean.
      temperature: () T of the soft-max template selection (reward units).
      init_mean, init_std: (P, W) the initial parameter policies (0 in padded entries).
      low, high: (P, W) parameter boxes (0 in padded entries).
      mask: (P, W) 1 where an entry is one of template p's k_p parameters.
    """

    state_metric: jax.Array
    beta: jax.Array
    lam: jax.Array
    eta_exp: jax.Array
    ridge: jax.Array
    alpha0: jax.Array
    mean_prior: jax.Array
    temperature: jax.Array
    init_mean: jax.Array
    init_std: jax.Array
    low: jax.Array
    high: jax.Array
    mask: jax.Array


@pytree_dataclass
class Model:
    """The learned estimates of all templates (leading P axis on every leaf but ``metrics``).

    Attributes:
      data: :class:`~mpjax.value.fqi.Transitions` (P, N, …): s, s_next (P, N, ds), a (P, N, W),
        r (P, N) discounted rewards, duration (P, N) seconds, terminal (P, N) the episode ended.
      centre: (P, ds) s̄_p, the mean of the valid states (coordinate origin).
      q: (P, N) Q̃, the last targets.
      u, u_exp: (P, N) the optimized weights (η = 1 and η = η_exp).
      v: (P, N) V_p(s_i).
      action_mean: (P, N, W) μ_p(s_i).
      forest: the stacked :class:`~mpjax.value.tree_kernels.Forest` (P, …) (tree kernel) or None.
      leaves: (P, N, M) the data's leaf indices in the forest (tree kernel) or None.
      metrics: dict of arrays (:func:`fit`).
    """

    data: Transitions
    centre: jax.Array
    q: jax.Array
    u: jax.Array
    u_exp: jax.Array
    v: jax.Array
    action_mean: jax.Array
    forest: Any
    leaves: Any
    metrics: dict


# ---------------------------------------------------------------------------------------------
# Parameters, buffers


def _stack(trees: list) -> Any:
    return jax.tree.map(lambda *xs: jnp.stack(xs), *trees)


def _pad_rows(name: str, rows: Any, sizes: tuple[int, ...], width: int, dtype) -> jax.Array:
    if len(rows) != len(sizes):
        raise ValueError(f"{name} has {len(rows)} entries; expected one per template ({len(sizes)})")
    out = np.zeros((len(sizes), width), np.float64)
    for p, (row, k) in enumerate(zip(rows, sizes, strict=True)):
        row = np.asarray(row, np.float64).reshape(-1)
        if row.shape != (k,):
            raise ValueError(f"{name}[{p}] has shape {row.shape}; expected ({k},), the template's parameters")
        out[p, :k] = row
    return jnp.asarray(out, dtype)


def check_library(library: TemplateLibrary) -> None:
    """``ValueError`` if the first decision or a non-terminal template has an empty allowed set A(σ)
    (an episode could not go on)."""
    if not isinstance(library, TemplateLibrary):
        raise ValueError(f"library is a {type(library).__name__}; expected a motion_templates.TemplateLibrary")
    table = np.asarray(library.allowed, bool)
    if not table[0].any():
        raise ValueError("library.allowed: the allowed set of the first decision is empty")
    for p, tpl in enumerate(library.templates):
        if not tpl.terminal and not table[p + 1].any():
            raise ValueError(f"library.allowed: the allowed set after the non-terminal template {tpl.name!r} is empty")


def default_params(
    library: TemplateLibrary,
    state_metric: ArrayLike,
    init_mean: Any,
    init_std: Any,
    low: Any,
    high: Any,
    *,
    beta: float = 0.2,
    lam: float = 0.025,
    eta_exp: float = 20.0,
    ridge: float = 1e-3,
    alpha0: float = 3.0,
    mean_prior: float = 0.1,
    temperature: float = 1.0,
    dtype: DTypeLike | None = None,
) -> Params:
    """Validated :class:`Params` with the thesis' constants (β = 0.2, λ = 0.025, η_exp = 20).

    Args:
      library: the template library (P templates of k_p parameters).
      state_metric: (P, ds) metrics D_p.
      init_mean, init_std, low, high: P vectors of length k_p each (padded to W here).
      beta, lam, eta_exp, ridge, alpha0, mean_prior, temperature: scalars (:class:`Params`).
      dtype: float dtype (default: JAX's default float).

    Raises:
      ValueError: wrong shapes, η_exp ≤ 0, λ < 0, β < 0, T ≤ 0, init_std < 0, low ≥ high.
    """
    dtype = jnp.result_type(float) if dtype is None else dtype
    check_library(library)
    sizes, width = library.param_sizes, library.n_params
    metric = np.asarray(state_metric, np.float64)
    if metric.ndim != 2 or metric.shape[0] != library.n_templates:
        raise ValueError(f"state_metric has shape {metric.shape}; expected ({library.n_templates}, ds)")
    if np.any(metric < 0) or not np.all(np.isfinite(metric)):
        raise ValueError("state_metric must be finite and ≥ 0 (0 drops a state dimension)")
    lo, hi = (_pad_rows(n, v, sizes, width, dtype) for n, v in (("low", low), ("high", high)))
    mask = np.zeros((len(sizes), width), np.float64)
    for p, k in enumerate(sizes):
        mask[p, :k] = 1.0
    if np.any((np.asarray(lo) >= np.asarray(hi)) & (mask > 0)):
        raise ValueError("low must be < high for every template parameter")
    std = _pad_rows("init_std", init_std, sizes, width, dtype)
    if np.any(np.asarray(std) < 0):
        raise ValueError("init_std must be ≥ 0")
    check_positive("eta_exp", eta_exp)
    check_positive("temperature", temperature)
    for name, value in (("beta", beta), ("lam", lam), ("ridge", ridge), ("alpha0", alpha0), ("mean_prior", mean_prior)):
        check_nonnegative(name, value)
    c = partial(jnp.asarray, dtype=dtype)
    return Params(
        state_metric=c(metric),
        beta=c(beta),
        lam=c(lam),
        eta_exp=c(eta_exp),
        ridge=c(ridge),
        alpha0=c(alpha0),
        mean_prior=c(mean_prior),
        temperature=c(temperature),
        init_mean=_pad_rows("init_mean", init_mean, sizes, width, dtype),
        init_std=std,
        low=lo,
        high=hi,
        mask=c(mask),
    )


def empty_buffers(
    library: TemplateLibrary, capacity: int, state_dim: int, dtype: DTypeLike = jnp.float32
) -> Transitions:
    """P empty buffers of ``capacity`` rows (extended states of size ``state_dim``)."""
    one = fqi.empty_transitions(capacity, state_dim, library.n_params, dtype)
    return jax.tree.map(lambda x: jnp.broadcast_to(x, (library.n_templates, *x.shape)), one)


def empty_model(config: Config, params: Params, data: Transitions) -> Model:
    """The model before any learning: V ≡ 0, π_p = the initial policies (no weights)."""
    p, n = data.r.shape
    z = jnp.zeros((p, n), data.r.dtype)
    forest = leaves = None
    if config.kernel == "tree":
        forest = _stack([tree_kernels.single_leaf_forest(config.n_trees, config.node_capacity)] * p)
        leaves = jnp.zeros((p, n, config.n_trees), jnp.int32)
    return Model(
        data=data,
        centre=jnp.zeros(data.s.shape[::2], data.r.dtype),
        q=z,
        u=z,
        u_exp=z,
        v=z,
        action_mean=jnp.zeros(data.a.shape, data.r.dtype),
        forest=forest,
        leaves=leaves,
        metrics={},
    )


# ---------------------------------------------------------------------------------------------
# Kernels of one template: sums Σ_j w(q, j) y_j and the bound's neighbourhood maximum


@pytree_dataclass
class TemplateKernel:
    """One template's kernel on its data: coordinates, validity, and either the dense Gaussian
    data kernel (N, N) or the trees with the data's leaf indices (N, M)."""

    x: jax.Array
    valid: jax.Array
    dense: Any
    forest: Any
    leaves: Any


def _coords(metric: jax.Array, centre: jax.Array, s: jax.Array) -> jax.Array:
    """x = √D (s − s̄) for states s (..., ds)."""
    lead = (1,) * (s.ndim - 1)
    return (s - centre.reshape(lead + centre.shape)) * jnp.sqrt(metric).reshape(lead + metric.shape)


def _gauss_kernel(x: jax.Array, valid: jax.Array) -> jax.Array:
    k = jnp.exp(-sq_dist_matrix(x, x, jnp.ones((x.shape[1],), x.dtype)))
    return jnp.where(valid[:, None] & valid[None, :], k, 0.0)


def template_kernel(config: Config, x: jax.Array, valid: jax.Array, forest: Any) -> TemplateKernel:
    if config.kernel == "gauss":
        return TemplateKernel(x=x, valid=valid, dense=_gauss_kernel(x, valid), forest=None, leaves=None)
    leaves = tree_kernels.leaves(forest, x)
    dense = None
    if config.capacity <= config.tree_dense_max:  # the (N, N) data kernel, built once per refit (Config)
        dense = jnp.where(valid[:, None] & valid[None, :], tree_kernels.kernel_matrix(leaves, leaves, x.dtype), 0.0)
    return TemplateKernel(x=x, valid=valid, dense=dense, forest=forest, leaves=leaves)


def _query_kernel(config: Config, x: jax.Array, valid: jax.Array, forest: Any, leaves: Any) -> TemplateKernel:
    """A kernel for queries only: no dense N × N data kernel; the tree kernel's data leaves as stored."""
    return TemplateKernel(x=x, valid=valid, dense=None, forest=forest, leaves=leaves)


def _data_sums(config: Config, kern: TemplateKernel, y: jax.Array) -> jax.Array:
    """(N, c): Σ_j w_ij valid_j y_j at the data states."""
    if kern.dense is not None:  # the Gaussian kernel, or the tree kernel up to Config.tree_dense_max rows
        return jnp.matmul(kern.dense, y.astype(kern.dense.dtype), precision=HIGHEST).astype(y.dtype)
    return tree_kernels.weighted_sums(kern.leaves, kern.leaves, kern.valid, y, config.node_capacity)


def _query_weights(config: Config, kern: TemplateKernel, xq: jax.Array) -> jax.Array:
    """(Q, N) kernel weights w_j(q) (valid columns only)."""
    if config.kernel == "gauss":
        k = jnp.exp(-sq_dist_matrix(xq, kern.x, jnp.ones((xq.shape[1],), xq.dtype)))
        return jnp.where(kern.valid[None, :], k, 0.0)
    lq = tree_kernels.leaves(kern.forest, xq)
    return jnp.where(kern.valid[None, :], tree_kernels.kernel_matrix(lq, kern.leaves, xq.dtype), 0.0)


def _leaf_max(config: Config, kern: TemplateKernel, query_leaves: jax.Array, y: jax.Array) -> jax.Array:
    """(Q,) max of y over the data sharing a leaf with the query in some tree (−inf if none)."""
    n, m = kern.leaves.shape
    cap = config.node_capacity
    ids = (kern.leaves + cap * jnp.arange(m, dtype=kern.leaves.dtype)[None, :]).reshape(-1)
    vals = jnp.broadcast_to(jnp.where(kern.valid, y, -jnp.inf)[:, None], (n, m)).reshape(-1)
    best = jax.ops.segment_max(vals, ids, num_segments=m * cap)
    best = jnp.where(jnp.isfinite(best), best, -jnp.inf)  # empty leaves give the dtype's lowest
    qids = query_leaves + cap * jnp.arange(m, dtype=query_leaves.dtype)[None, :]
    return jnp.max(best[qids], axis=1)


def _fit_at(
    config: Config, kern: TemplateKernel, xq: jax.Array, y: jax.Array, u: jax.Array, ridge, at_data: bool = False
) -> tuple:
    """Local linear fit of targets y (N, k) with weights w_j(q) u_j at the queries xq (Q, ds)
    (``at_data``: the queries are the data states, whose tree leaves are known).

    Returns (prediction (Q, k), Σ_j w_j(q) u_j (Q,), near-max of y[:, 0] (Q,) over w_j(q) > threshold,
    nearest valid sample's y[:, 0] (Q,)).
    """
    cols = moment_columns(kern.x, y, jnp.where(kern.valid, u, 0.0))
    thr = config.bound_threshold

    if at_data and kern.dense is not None:  # the stored data kernel
        m = jnp.matmul(kern.dense, cols.astype(kern.dense.dtype), precision=HIGHEST).astype(cols.dtype)
        # trees: w > thr is "shares a leaf in some tree" (w ≥ 1/M > thr, Config checks), as _leaf_max
        near = jnp.max(jnp.where(kern.dense > thr, y[None, :, 0], -jnp.inf), axis=1)
        nearest = y[:, 0]  # a data state is its own nearest sample
    elif config.kernel == "gauss":
        ones = jnp.ones((xq.shape[1],), xq.dtype)

        def block(q):
            d2 = jnp.where(kern.valid[None, :], sq_dist_matrix(q, kern.x, ones), jnp.inf)
            w = jnp.exp(-d2)
            m = jnp.matmul(w, cols, precision=HIGHEST)
            near = jnp.max(jnp.where(w > thr, y[None, :, 0], -jnp.inf), axis=1)
            nearest = y[jnp.argmin(d2, axis=1), 0]  # by distance: far queries underflow every weight
            return m, near, nearest

        m, near, nearest = map_chunks(block, xq, config.query_chunk)
    else:
        lq = kern.leaves if at_data else tree_kernels.leaves(kern.forest, xq)
        if xq.shape[0] <= _DENSE_TREE_QUERIES:  # a decision's query: the (Q, N) weights are cheaper than leaf tables
            w = jnp.where(kern.valid[None, :], tree_kernels.kernel_matrix(lq, kern.leaves, xq.dtype), 0.0)
            m = jnp.matmul(w, cols, precision=HIGHEST)
        else:
            m = tree_kernels.weighted_sums(lq, kern.leaves, kern.valid, cols, config.node_capacity)
        # the bound's neighbourhood: samples sharing a leaf in some tree (weight ≥ 1/M > threshold; Config checks)
        near = _leaf_max(config, kern, lq, y[:, 0])  # every leaf holds a training sample
        nearest = near
    pred, total = solve_moments(m, xq, y.shape[1], ridge, config.ridge_form)
    return pred, total, near, nearest


def value_at(
    config: Config, kern: TemplateKernel, xq: jax.Array, q: jax.Array, u: jax.Array, ridge, at_data: bool = False
) -> jax.Array:
    """V(q) (Q,): the u-weighted local linear fit of Q̃, bounded above by the nearby targets (§7.3);
    0 for a template without data (``at_data``: xq is ``kern.x``)."""
    pred, _, near, nearest = _fit_at(config, kern, xq, q[:, None], u, ridge, at_data)
    bound = jnp.where(near > -jnp.inf, near, nearest)
    v = jnp.minimum(pred[:, 0], bound)
    worst = jnp.min(jnp.where(kern.valid, q, jnp.inf))
    v = jnp.where(jnp.isfinite(v), v, worst)
    return jnp.where(jnp.any(kern.valid), v, 0.0)


# ---------------------------------------------------------------------------------------------
# Optimized LAWER (Eqs. 7.6–7.9) on one template


def objective(w: jax.Array, q: jax.Array, v: jax.Array, u: jax.Array, lam, eta, valid: jax.Array) -> jax.Array:
    """C(u) of thesis Eq. 7.8 with V held fixed, from a dense kernel w (N, N) (for tests and metrics).

    Args:
      w: (N, N) symmetric kernel on the data. q, v, u: (N,). lam, eta: (). valid: (N,) bool.
    """
    f = valid.astype(q.dtype)
    z = jnp.maximum(jnp.sum(jnp.abs(q) * f) / jnp.maximum(jnp.sum(f), 1.0), jnp.finfo(q.dtype).tiny)
    u = u * f
    wv = w * f[:, None] * f[None, :]
    rho = jnp.maximum(wv.sum(axis=1), jnp.finfo(q.dtype).tiny)
    act = wv @ u
    return jnp.sum(u * (q - v)) / z - lam * jnp.sum(f * jnp.square(act - eta) / rho)  # thesis Eq. 7.8


def objective_gradient(w: jax.Array, q: jax.Array, v: jax.Array, u: jax.Array, lam, eta, valid: jax.Array) -> jax.Array:
    """∂C/∂u of thesis Eq. 7.9 (closed form; equals ``jax.grad(objective, argnums=3)`` on valid rows)."""
    f = valid.astype(q.dtype)
    z = jnp.maximum(jnp.sum(jnp.abs(q) * f) / jnp.maximum(jnp.sum(f), 1.0), jnp.finfo(q.dtype).tiny)
    wv = w * f[:, None] * f[None, :]
    rho = jnp.maximum(wv.sum(axis=1), jnp.finfo(q.dtype).tiny)
    err = f * (wv @ (u * f) - eta) / rho
    return f * ((q - v) / z - 2.0 * lam * (wv.T @ err))  # thesis Eq. 7.9


def ascent_steps(config: Config, kern: TemplateKernel, q, v, u, etas, lam, n_steps: int) -> jax.Array:
    """``n_steps`` steps of §7.6 on the columns of u (N, c) (one η per column), V fixed."""
    valid = kern.valid
    f = valid.astype(q.dtype)[:, None]
    tiny = jnp.finfo(q.dtype).tiny
    z = jnp.maximum(jnp.sum(jnp.abs(q) * f[:, 0]) / jnp.maximum(jnp.sum(f), 1.0), tiny)
    rho = jnp.maximum(_data_sums(config, kern, f)[:, 0], tiny)[:, None]
    adv = f * ((q - v) / z)[:, None]

    def step(_, u):
        err = f * (_data_sums(config, kern, u) - etas[None, :]) / rho
        g = f * (adv - 2.0 * lam * _data_sums(config, kern, err))  # thesis Eq. 7.9 (w symmetric)
        top = jnp.max(jnp.abs(g), axis=0, keepdims=True)
        alpha = jnp.where(top > 0, config.step / jnp.maximum(top, tiny), 0.0)  # largest change = 0.01
        return f * jnp.clip(u + alpha * g, 0.0, 1.0)

    return lax.fori_loop(0, n_steps, step, u)


def activation_error(config: Config, kern: TemplateKernel, u: jax.Array, eta) -> jax.Array:
    """() mean |Σ_j w_ij u_j − η| over the valid states (how well the Eq. 7.7 constraint holds)."""
    f = kern.valid.astype(u.dtype)
    act = _data_sums(config, kern, (u * f)[:, None])[:, 0]
    return jnp.sum(f * jnp.abs(act - eta)) / jnp.maximum(jnp.sum(f), 1.0)


def optimize_weights(
    config: Config, kern: TemplateKernel, q: jax.Array, u0: jax.Array, lam, eta_exp, ridge
) -> tuple[jax.Array, jax.Array]:
    """Optimized LAWER on one template with a fixed kernel (the Gaussian path; §7.6 steps 1–4).

    Args:
      kern: the template's kernel; q: (N,) Q̃; u0: (N, 2) initial [u, u^exp].

    Returns:
      (u (N, 2), V (N,) at the data states from the final u).
    """
    etas = jnp.stack([jnp.ones((), q.dtype), jnp.asarray(eta_exp, q.dtype)])

    def chunk(_, u):
        v = value_at(config, kern, kern.x, q, u[:, 0], ridge, True)  # V re-estimated every M_opt steps
        return ascent_steps(config, kern, q, v, u, etas, lam, config.m_opt)

    u = lax.fori_loop(0, config.n_chunks, chunk, u0)
    return u, value_at(config, kern, kern.x, q, u[:, 0], ridge, True)


def _initial_weights(config: Config, kern: TemplateKernel, eta_exp) -> jax.Array:
    f = kern.valid.astype(kern.x.dtype)
    rho = jnp.maximum(_data_sums(config, kern, f[:, None])[:, 0], jnp.finfo(f.dtype).tiny)
    return f[:, None] * jnp.clip(jnp.stack([1.0 / rho, eta_exp / rho], axis=1), 0.0, 1.0)


# ---------------------------------------------------------------------------------------------
# SMDP targets over the library


def _allowed_after(library: TemplateLibrary) -> np.ndarray:
    """(P, P) bool: q ∈ A after template p (row p + 1 of the library's table)."""
    return np.asarray(library.allowed, bool)[1:]


def _kernels(config: Config, params: Params, model: Model) -> TemplateKernel:
    x = jax.vmap(_coords)(params.state_metric, model.centre, model.data.s)
    return jax.vmap(partial(template_kernel, config))(x, model.data.valid, model.forest)


def _sources(library: TemplateLibrary) -> tuple[np.ndarray, np.ndarray]:
    """For every template q, the templates p after which q is allowed, padded: indices (P, L) and mask
    (P, L), L the largest such set (≥ 1)."""
    allowed = _allowed_after(library)  # (Pp, Pq)
    lists = [np.flatnonzero(allowed[:, q]) for q in range(library.n_templates)]
    width = max(1, max(len(x) for x in lists))
    index = np.zeros((library.n_templates, width), np.int32)
    mask = np.zeros((library.n_templates, width), bool)
    for q, x in enumerate(lists):
        index[q, : len(x)], mask[q, : len(x)] = x, True
    return index, mask


def _bootstrap(
    config: Config, params: Params, library: TemplateLibrary, model: Model, kerns: TemplateKernel
) -> jax.Array:
    """(P, N) max_{q ∈ A(p)} V_q(s'_i) for every sample of every template (−inf where A(p) = ∅).

    V_q is evaluated only at the successors of the templates p that q may follow (the allowed pairs).
    """
    d = model.data
    p_, n = d.r.shape
    index, mask = _sources(library)

    def per_template(metric, centre, kern, q, u, sources):
        xq = _coords(metric, centre, d.s_next[sources].reshape(sources.shape[0] * n, -1))
        return value_at(config, kern, xq, q, u, params.ridge).reshape(sources.shape[0], n)

    vq = jax.vmap(per_template)(params.state_metric, model.centre, kerns, model.q, model.u, jnp.asarray(index))
    vq = jnp.where(jnp.asarray(mask)[:, :, None], vq, -jnp.inf)  # (Pq, L, N)
    boot = jnp.full((p_, n), -jnp.inf, vq.dtype)
    return boot.at[jnp.asarray(index).reshape(-1)].max(vq.reshape(-1, n))


def _targets(params: Params, data: Transitions, boot: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Q̃ (P, N) of Eq. 7.4 / §7.4 and the number of non-finite targets replaced by the worst."""
    cont = jnp.where(data.terminal | ~jnp.isfinite(boot), 0.0, jnp.exp(-params.beta * data.duration) * boot)
    y = jnp.where(data.valid, data.r + cont, 0.0)
    finite = jnp.isfinite(y)
    worst = jnp.min(jnp.where(finite & data.valid, y, jnp.inf), axis=1, keepdims=True)
    worst = jnp.where(jnp.isfinite(worst), worst, 0.0)
    bad = data.valid & ~finite
    return jnp.where(data.valid, jnp.where(finite, y, worst), 0.0), jnp.sum(bad.astype(jnp.int32))


def _centres(data: Transitions) -> jax.Array:
    f = data.valid.astype(data.s.dtype)[..., None]
    return jnp.sum(data.s * f, axis=1) / jnp.maximum(jnp.sum(f, axis=1), 1.0)


def _finish(config: Config, params: Params, model: Model, kerns: TemplateKernel) -> Model:
    """μ_p(s_i) at the data (for the covariance of π_p) from the final weights."""

    def per_template(kern, a, u, mu0):
        pred, total, _, _ = _fit_at(config, kern, kern.x, a, u, params.ridge, True)
        mean = (total[:, None] * pred + params.mean_prior * mu0[None, :]) / (total[:, None] + params.mean_prior)
        return jnp.where(kern.valid[:, None], mean, 0.0)

    mean = jax.vmap(per_template)(kerns, model.data.a, model.u, params.init_mean)
    return dataclasses.replace(model, action_mean=mean)


def _fqi_iteration_gauss(config, params, library, model, kerns, first):
    boot = _bootstrap(config, params, library, model, kerns)
    q, n_bad = _targets(params, model.data, boot)
    u0 = jax.vmap(partial(_initial_weights, config), in_axes=(0, None))(kerns, params.eta_exp)
    u0 = jnp.where(first, u0, jnp.stack([model.u, model.u_exp], axis=-1))
    u, v = jax.vmap(lambda k, qq, uu: optimize_weights(config, k, qq, uu, params.lam, params.eta_exp, params.ridge))(
        kerns, q, u0
    )
    new = dataclasses.replace(model, q=q, u=u[..., 0], u_exp=u[..., 1], v=v)
    return new, _iteration_metrics(config, params, model, new, kerns, n_bad)


def _iteration_metrics(config, params, old: Model, new: Model, kerns, n_bad) -> dict:
    f = new.data.valid.astype(new.q.dtype)
    count = jnp.maximum(jnp.sum(f), 1.0)
    act = jax.vmap(partial(activation_error, config), in_axes=(0, 0, None))(kerns, new.u, 1.0)
    return {
        "delta_v": jnp.sum(f * jnp.abs(new.v - old.v)) / count,
        "v_mean": jnp.sum(f * new.v) / count,
        "activation_error": act,  # (P,)
        "n_nonfinite": n_bad,
    }


@partial(jax.jit, static_argnums=(0, 2))
def _fit_gauss(config: Config, params: Params, library: TemplateLibrary, data: Transitions) -> Model:
    model = empty_model(config, params, data)
    model = dataclasses.replace(model, centre=_centres(data))
    kerns = _kernels(config, params, model)

    def body(carry, k):
        new, metrics = _fqi_iteration_gauss(config, params, library, carry, kerns, k == 0)
        return new, metrics

    model, metrics = lax.scan(body, model, jnp.arange(config.n_fqi))
    model = _finish(config, params, model, kerns)
    return dataclasses.replace(model, metrics=metrics)


# Tree kernel: host loop around jitted pieces -------------------------------------------------


@partial(jax.jit, static_argnums=(0, 2))
def _tree_targets(config, params, library, model):
    kerns = _kernels(config, params, model)
    boot = _bootstrap(config, params, library, model, kerns)
    return _targets(params, model.data, boot)


@partial(jax.jit, static_argnums=(0,))
def _tree_initial_weights(config, params, model):
    kerns = _kernels(config, params, model)
    return jax.vmap(partial(_initial_weights, config), in_axes=(0, None))(kerns, params.eta_exp)


@partial(jax.jit, static_argnums=(0,))
def _tree_value(config, params, model, q, u):
    kerns = _kernels(config, params, model)
    return jax.vmap(lambda k, qq, uu: value_at(config, k, k.x, qq, uu, params.ridge, True))(kerns, q, u)


@partial(jax.jit, static_argnums=(0,))
def _tree_chunk(config, params, model, q, u):
    """V at the current trees, M_opt steps of §7.6 on u, and V again (one kernel build)."""
    kerns = _kernels(config, params, model)
    etas = jnp.stack([jnp.ones((), q.dtype), params.eta_exp.astype(q.dtype)])

    def value(uu):
        return jax.vmap(lambda k, qq, w: value_at(config, k, k.x, qq, w, params.ridge, True))(kerns, q, uu)

    v = value(u[..., 0])
    u = jax.vmap(lambda k, qq, vv, uu: ascent_steps(config, k, qq, vv, uu, etas, params.lam, config.m_opt))(
        kerns, q, v, u
    )
    return u, value(u[..., 0])


@partial(jax.jit, static_argnums=(0,))
def _tree_finish(config, params, model, old_v, n_bad):
    kerns = _kernels(config, params, model)
    done = dataclasses.replace(_finish(config, params, model, kerns), leaves=kerns.leaves)
    old = dataclasses.replace(model, v=old_v)
    return done, _iteration_metrics(config, params, old, model, kerns, n_bad)


_THREAD_WARNING_SILENCED = False


def _silence_sklearn_thread_warning() -> None:
    """scikit-learn warns once per tree that its ``delayed`` runs outside its ``Parallel`` when a
    forest is fit from a worker thread (its config is then the thread's default, which is ours)."""
    global _THREAD_WARNING_SILENCED
    if not _THREAD_WARNING_SILENCED:
        warnings.filterwarnings("ignore", message=r"`sklearn\.utils\.parallel\.delayed`", category=UserWarning)
        _THREAD_WARNING_SILENCED = True


def _thread_map(fn, n: int, threads: int | None) -> list:
    """[fn(0), …, fn(n − 1)], on up to ``threads`` host threads (None: n; 1: in turn, no pool)."""
    if n == 1 or threads == 1:
        return [fn(i) for i in range(n)]
    _silence_sklearn_thread_warning()
    with concurrent.futures.ThreadPoolExecutor(max_workers=min(n, threads or n)) as pool:
        return list(pool.map(fn, range(n)))


def _refit_forests(config: Config, params: Params, model: Model, y: jax.Array, seed: int) -> Any:
    """Fit every template's trees on (x_i → y_i) on the host (scikit-learn), up to
    ``config.refit_threads`` templates side by side (the fits release the GIL; each forest's seed
    is ``seed + p``, so the result does not depend on the thread count)."""
    x = np.asarray(jax.vmap(_coords)(params.state_metric, model.centre, model.data.s))
    yy, valid = np.asarray(y), np.asarray(model.data.valid)

    def one(p: int) -> Any:
        return tree_kernels.fit_forest(
            x[p],
            yy[p],
            valid[p],
            n_trees=config.n_trees,
            n_min=max(config.n_min, 2),
            seed=seed + p,
            node_capacity=config.node_capacity,
            n_jobs=config.n_jobs,
        )

    return _stack(_thread_map(one, x.shape[0], config.refit_threads))


def _fit_tree(config: Config, params: Params, library: TemplateLibrary, data: Transitions, seed: int) -> Model:
    model = empty_model(config, params, data)
    model = dataclasses.replace(model, centre=_centres(data))
    history: list[dict] = []
    for k in range(config.n_fqi):
        q, n_bad = _tree_targets(config, params, library, model)
        if k == 0:  # V_0 = 0 is constant: the first trees regress the first targets
            model = dataclasses.replace(model, forest=_refit_forests(config, params, model, q, seed))
            u = _tree_initial_weights(config, params, model)
        else:
            u = jnp.stack([model.u, model.u_exp], axis=-1)
        if k > 0:  # the first refit's targets: V of the last trees at this iteration's Q̃
            v = _tree_value(config, params, model, q, u[..., 0])
        for c in range(config.n_chunks):
            if c > 0 or k > 0:  # re-fit the trees on the current V (every M_opt steps)
                model = dataclasses.replace(
                    model, forest=_refit_forests(config, params, model, v, seed + 7919 * (k * config.n_chunks + c))
                )
            u, v = _tree_chunk(config, params, model, q, u)
        old_v = model.v
        model = dataclasses.replace(model, q=q, u=u[..., 0], u_exp=u[..., 1], v=v)
        model, metrics = _tree_finish(config, params, model, old_v, n_bad)
        history.append(metrics)
    metrics = jax.tree.map(lambda *xs: jnp.stack(xs), *history)
    return dataclasses.replace(model, metrics=metrics)


def _check_fit_args(config: Config, params: Params, library: TemplateLibrary, data: Transitions) -> None:
    if not isinstance(data, Transitions) or data.s.ndim != 3:
        raise ValueError("data must be stacked fqi.Transitions with a leading template axis (P, N, ds)")
    p, n, ds = data.s.shape
    if p != library.n_templates or n != config.capacity or data.a.shape[-1] != library.n_params:
        raise ValueError(
            f"data has shape (P={p}, N={n}, W={data.a.shape[-1]}); expected (P={library.n_templates}, "
            f"N=config.capacity={config.capacity}, W={library.n_params})"
        )
    if params.state_metric.shape != (p, ds):
        raise ValueError(f"params.state_metric has shape {params.state_metric.shape}; expected ({p}, {ds})")


def fit(config: Config, params: Params, library: TemplateLibrary, data: Transitions, seed: int = 0) -> Model:
    """SMDP-FQI with optimized LAWER over all templates: L iterations from V_0 = 0 (§7.7).

    Gaussian kernel: one jitted call (compiles once per config, library, capacity, dtype).
    Tree kernel: a host loop (scikit-learn refits every M_opt steps; ``seed`` seeds them).

    Args:
      config: :class:`Config`; params: :class:`Params`; library: the templates (static).
      data: P stacked buffers (:func:`empty_buffers`, :func:`add_episodes`).
      seed: the tree kernel's random seed (unused by the Gaussian kernel).

    Returns:
      :class:`Model` with ``metrics`` of (L,) arrays: ``delta_v``, ``v_mean``, ``n_nonfinite``
      and ``activation_error`` (L, P) (mean |Σ_j w_ij u_j − 1|).
    """
    _check_fit_args(config, params, library, data)
    if config.kernel == "gauss":
        return _fit_gauss(config, params, library, data)
    return _fit_tree(config, params, library, data, seed)


# ---------------------------------------------------------------------------------------------
# Values, policy, template choice


def values(config: Config, params: Params, model: Model, s: jax.Array) -> jax.Array:
    """(P,) V_p(s) of every template at one extended state s (ds,). Traceable."""

    def per_template(metric, centre, x_data, valid, forest, leaves, q, u):
        kern = _query_kernel(config, x_data, valid, forest, leaves)
        xq = _coords(metric, centre, s)[None, :]
        return value_at(config, kern, xq, q, u, params.ridge)[0]

    x = jax.vmap(_coords)(params.state_metric, model.centre, model.data.s)
    return jax.vmap(per_template)(
        params.state_metric, model.centre, x, model.data.valid, model.forest, model.leaves, model.q, model.u
    )


def policy(config: Config, params: Params, model: Model, s: jax.Array) -> tuple[jax.Array, jax.Array]:
    """π_p(w | s) of every template at one extended state s (ds,): means (P, W) and Cholesky
    factors (P, W, W) of the covariances (module notation). Traceable."""

    def per_template(metric, centre, x_data, valid, forest, leaves, a, u, u_exp, mu_data, mu0, std0, low, high, mask):
        kern = _query_kernel(config, x_data, valid, forest, leaves)
        xq = _coords(metric, centre, s)[None, :]
        pred, total, _, _ = _fit_at(config, kern, xq, a, u, params.ridge)
        mean = (total[0] * pred[0] + params.mean_prior * mu0) / (total[0] + params.mean_prior)
        mean = jnp.where(jnp.isfinite(mean), mean, mu0)
        mean = mask * jnp.clip(mean, low, high)
        w = _query_weights(config, kern, xq)[0] * jnp.where(valid, u_exp, 0.0)  # (N,)
        dev = (a - mu_data) * mask[None, :]
        scatter = jnp.einsum("n,ni,nj->ij", w, dev, dev, precision=HIGHEST)
        cov = (params.alpha0 * jnp.diag(jnp.square(std0)) + scatter) / (params.alpha0 + jnp.sum(w))
        cov = cov * mask[:, None] * mask[None, :]
        return mean, jittered_cholesky(cov) * mask[:, None]

    x = jax.vmap(_coords)(params.state_metric, model.centre, model.data.s)
    return jax.vmap(per_template)(
        params.state_metric,
        model.centre,
        x,
        model.data.valid,
        model.forest,
        model.leaves,
        model.data.a,
        model.u,
        model.u_exp,
        model.action_mean,
        params.init_mean,
        params.init_std,
        params.low,
        params.high,
        params.mask,
    )


@pytree_dataclass
class ChooseParams:
    """The traced parameter of :class:`Chooser`: the model, the learner's params and whether to explore."""

    model: Model
    params: Params
    explore: jax.Array


@config_dataclass
class Chooser:
    """The executor's ``choose`` (:mod:`mpjax.primitives.smdp`): m_p by soft-max over V_p(σ_k)
    (p ∈ A(σ_k)), w_p ~ π_p(w | s) clipped to the box; greedy (explore = False): argmax V_p and
    the mean. Hashable (static); its parameter is a :class:`ChooseParams`."""

    config: Config

    def __call__(self, cp: ChooseParams, key: Key, decision: smdp.Decision) -> tuple[jax.Array, jax.Array]:
        params, model = cp.params, cp.model
        s = jnp.concatenate([decision.obs, decision.last_action]).astype(model.q.dtype)
        v = values(self.config, params, model, s)
        logits = jnp.where(
            decision.allowed, (v - jnp.max(jnp.where(decision.allowed, v, -jnp.inf))) / params.temperature, -jnp.inf
        )
        logits = jnp.where(jnp.any(decision.allowed), logits, 0.0)
        k_template, k_params = jax.random.split(key)
        index = jnp.where(cp.explore, jax.random.categorical(k_template, logits), jnp.argmax(logits)).astype(jnp.int32)
        means, chols = policy(self.config, params, model, s)
        mean, chol = means[index], chols[index]
        noise = chol @ jax.random.normal(k_params, mean.shape, mean.dtype)
        w = jnp.where(cp.explore, mean + noise, mean)
        w = params.mask[index] * jnp.clip(w, params.low[index], params.high[index])
        return index, w


# ---------------------------------------------------------------------------------------------
# Data collection through the rollout engine


def collect(
    key: Key,
    task: Task,
    library: TemplateLibrary,
    config: Config,
    params: Params,
    model: Model,
    n_episodes: int,
    *,
    explore: bool | jax.Array = True,
    executor_config: smdp.ExecutorConfig | None = None,
) -> smdp.SMDPEpisode:
    """B episodes of ``task`` with the model's template policy (one compiled rollout; batched leaves)."""
    keys = jax.random.split(key, n_episodes)
    model = dataclasses.replace(model, metrics={})  # one pytree structure before and after a fit
    cp = ChooseParams(model=model, params=params, explore=jnp.asarray(explore))
    return smdp.run_episodes(keys, task, library, Chooser(config), cp, beta=params.beta, config=executor_config)


@dataclasses.dataclass(frozen=True)
class _Flat:
    valid: jax.Array
    template: jax.Array
    params: jax.Array
    start_obs: jax.Array
    start_action: jax.Array
    next_obs: jax.Array
    next_action: jax.Array
    duration: jax.Array
    discounted_reward: jax.Array
    done: jax.Array
    terminated: jax.Array
    truncated: jax.Array


def add_episodes(data: Transitions, library: TemplateLibrary, episodes: smdp.SMDPEpisode) -> tuple[Transitions, dict]:
    """Append the template executions of B episodes to the P buffers (jittable).

    A segment of template p becomes ⟨[o, u_t], w, r^β, d, [o', u_t'], e⟩ in H_p, e = the task
    terminated in it or its template is terminal and ended the episode. Not stored
    (counted): segments with a non-finite reward, state or parameter, and segments cut by the
    horizon (or by non-finite values) before their duration unless their template is terminal
    or the task's termination ended them.

    Returns:
      (buffers, {"n_added" (P,), "n_truncated" (), "n_nonfinite" ()}).
    """
    seg = episodes.segments
    names = [f.name for f in dataclasses.fields(_Flat)]
    flat = _Flat(**{n: getattr(seg, n).reshape((-1, *getattr(seg, n).shape[2:])) for n in names})
    s = jnp.concatenate([flat.start_obs, flat.start_action], axis=-1).astype(data.s.dtype)
    s_next = jnp.concatenate([flat.next_obs, flat.next_action], axis=-1).astype(data.s.dtype)
    terminal_template = jnp.asarray([t.terminal for t in library.templates])[
        jnp.clip(flat.template, 0, library.n_templates - 1)
    ]
    finite = (
        jnp.isfinite(flat.discounted_reward)
        & jnp.all(jnp.isfinite(s), axis=-1)
        & jnp.all(jnp.isfinite(s_next), axis=-1)
        & jnp.all(jnp.isfinite(flat.params), axis=-1)
    )
    complete = ~flat.truncated | terminal_template | flat.terminated
    keep = flat.valid & finite & complete
    batch = Transitions(
        s=s,
        a=flat.params.astype(data.a.dtype),
        r=jnp.where(keep, flat.discounted_reward, 0.0).astype(data.r.dtype),
        s_next=jnp.where(keep[:, None], s_next, 0.0),
        duration=flat.duration.astype(data.duration.dtype),
        terminal=flat.terminated | (flat.done & terminal_template),  # module docstring: artificial ends bootstrap
        valid=keep,
        stamp=jnp.zeros_like(flat.template),
    )
    per = jnp.arange(library.n_templates)[:, None] == flat.template[None, :]  # (P, B·K)

    def put(buf, mask):
        return fqi.append(buf, dataclasses.replace(batch, valid=keep & mask))

    new = jax.vmap(put)(data, per)
    counts = {
        "n_added": jnp.sum((per & keep[None, :]).astype(jnp.int32), axis=1),
        "n_truncated": jnp.sum((flat.valid & finite & ~complete).astype(jnp.int32)),
        "n_nonfinite": jnp.sum((flat.valid & ~finite).astype(jnp.int32)),
    }
    return new, counts


# ---------------------------------------------------------------------------------------------
# The learning cycle (§7.7): collect L exploring episodes + 1 greedy, append, fit


@pytree_dataclass
class Learner:
    """The state of one learning trial: the P buffers and the current model."""

    data: Transitions
    model: Model


def init_learner(config: Config, params: Params, library: TemplateLibrary, task: Task) -> Learner:
    """Empty buffers (extended states [o, u_t]) and the initial model of ``task``."""
    dtype = params.beta.dtype
    data = empty_buffers(library, config.capacity, task.spec.obs_dim + task.spec.action_dim, dtype)
    return Learner(data=data, model=empty_model(config, params, data))


def _cycle_metrics(explore: smdp.SMDPEpisode, greedy: smdp.SMDPEpisode, counts: dict, model: Model) -> dict:
    last = jax.tree.map(lambda x: x[-1], model.metrics)
    return {
        "greedy_return": greedy.trajectory.episode_return[0],
        "greedy_templates": greedy.segments.template[0],
        "greedy_valid": greedy.segments.valid[0],
        "explore_return": jnp.mean(explore.trajectory.episode_return),
        "n_added": counts["n_added"],
        "n_truncated": counts["n_truncated"],
        "n_nonfinite": counts["n_nonfinite"],
        "n_data": jnp.sum(model.data.valid.astype(jnp.int32), axis=1),
        "delta_v": last["delta_v"],
        "activation_error": last["activation_error"],
    }


def _cycle_gauss(key, task, library, config, params, learner, n_episodes, executor_config):
    k_explore, k_greedy = jax.random.split(key)
    eps = collect(k_explore, task, library, config, params, learner.model, n_episodes, executor_config=executor_config)
    data, counts = add_episodes(learner.data, library, eps)
    model = _fit_gauss(config, params, library, data)
    greedy = collect(k_greedy, task, library, config, params, model, 1, explore=False, executor_config=executor_config)
    return Learner(data=data, model=dataclasses.replace(model, metrics={})), _cycle_metrics(eps, greedy, counts, model)


@partial(jax.jit, static_argnames=("library", "config", "n_episodes", "executor_config"))
def _cycles_gauss_batch(keys, task, library, config, params, learners, n_episodes, executor_config):
    return jax.vmap(lambda k, lr: _cycle_gauss(k, task, library, config, params, lr, n_episodes, executor_config))(
        keys, learners
    )


def cycle(
    key: Key,
    task: Task,
    library: TemplateLibrary,
    config: Config,
    params: Params,
    learner: Learner,
    n_episodes: int,
    *,
    executor_config: smdp.ExecutorConfig | None = None,
    seed: int = 0,
) -> tuple[Learner, dict]:
    """One data-collection / learning cycle of §7.7 for one trial.

    Collect ``n_episodes`` exploring episodes with the current model, append their template
    executions, fit (L FQI iterations from V_0 = 0), run one greedy episode.

    Returns:
      (learner, metrics): ``greedy_return`` () (the greedy episode's undiscounted return),
      ``greedy_templates`` (K,), ``greedy_valid`` (K,), ``explore_return`` (), ``n_added`` (P,),
      ``n_truncated``, ``n_nonfinite``, ``n_data`` (P,), ``delta_v``, ``activation_error`` (P,).
    """
    check_int("n_episodes", n_episodes, 1)
    if config.kernel == "gauss":
        keys = key[None]
        learners = jax.tree.map(lambda x: x[None], learner)
        out, metrics = _cycles_gauss_batch(keys, task, library, config, params, learners, n_episodes, executor_config)
        return jax.tree.map(lambda x: x[0], out), jax.tree.map(lambda x: x[0], metrics)
    k_explore, k_greedy = jax.random.split(key)
    eps = collect(k_explore, task, library, config, params, learner.model, n_episodes, executor_config=executor_config)
    data, counts = _add_jit(learner.data, library, eps)
    model = _fit_tree(config, params, library, data, seed)
    greedy = collect(k_greedy, task, library, config, params, model, 1, explore=False, executor_config=executor_config)
    metrics = _cycle_metrics(eps, greedy, counts, model)
    return Learner(data=data, model=dataclasses.replace(model, metrics={})), metrics


_add_jit = jax.jit(add_episodes, static_argnums=1)


def cycle_batch(
    keys: jax.Array,
    task: Task,
    library: TemplateLibrary,
    config: Config,
    params: Params,
    learners: Learner,
    n_episodes: int,
    *,
    executor_config: smdp.ExecutorConfig | None = None,
    seed: int = 0,
    threads: int | None = None,
) -> tuple[Learner, dict]:
    """:func:`cycle` for B trials (leading axis on ``keys`` and every leaf of ``learners``): one
    compiled call (vmap) for the Gaussian kernel; for the tree kernel one host thread per trial
    (up to ``threads``; None: B), so that one trial's scikit-learn refits (which release the GIL)
    overlap the others' and their device steps. Each trial's result does not depend on ``threads``."""
    check_int("n_episodes", n_episodes, 1)
    if config.kernel == "gauss":
        return _cycles_gauss_batch(keys, task, library, config, params, learners, n_episodes, executor_config)
    n = keys.shape[0]
    if threads is not None:
        check_int("threads", threads, 1)

    def one(b: int) -> tuple[Learner, dict]:
        return cycle(
            keys[b],
            task,
            library,
            config,
            params,
            jax.tree.map(lambda x: x[b], learners),
            n_episodes,
            executor_config=executor_config,
            seed=seed + 1000 * b,
        )

    outs = _thread_map(one, n, threads)
    return jax.tree.map(lambda *xs: jnp.stack(xs), *[o[0] for o in outs]), jax.tree.map(
        lambda *xs: jnp.stack(xs), *[o[1] for o in outs]
    )
