r"""Benchmark ``mt-fqi``: one SMDP-FQI iteration with optimized LAWER over the 1-link swing-up's motion
templates (thesis Ch. 7, Eqs. 7.4, 7.8, 7.9) vs a NumPy/scikit-learn float64 reference.

Work unit: one FQI iteration over all templates, ``mt_fqi.fit(config, params, library, data)`` with
``Config(n_fqi=1, n_opt=1000, m_opt=100, capacity=N)`` on the library ``mt.torque_templates()``
(P = 6 templates m0–m5, extended state [θ, θ̇, u_t] (ds = 3), W = 3 padded parameters) with the
constants of ``tasks/experiments/mt_rl.py``'s ``SWINGUP`` (β = 0.2, λ = 0.025, η_exp = 20, ridge
10⁻³, state metric (30, 3, 0), (30, 3, 1) for m2/m4). Buffer sizes: a total of 10³, 10⁴, 5·10⁴
decisions spread over the 6 templates (``capacity`` N = ⌈total/6⌉ each, every row valid, so
6 N rows in all). The iteration: the cross-template bootstrap max_{q ∈ A(p)} V_q(s'_i), the
targets of Eq. 7.4, N_opt = 1000 steps of Eq. 7.9 on the two weight columns (η = 1, η_exp) with V
re-estimated every M_opt = 100 steps, the final μ_p(s_i) fit. As in ``fit``, the first (here the
only) iteration starts from V_0 = 0 and u = clip(η/ρ, 0, 1).

Data: **synthetic** (the cost does not depend on the values): θ ~ U[−π, π), θ̇ ~ N(0, 3²),
u_t ~ U[−5, 5], parameters uniform in the template boxes (``SWINGUP.low``/``high``, 0 in padded
entries), durations d ~ U[0.1, 1] s, successors θ' = θ + 0.5 ε₁, θ̇' = θ̇ + ε₂ (ε ~ N(0, 1)),
u'_t ~ U[−5, 5], rewards −(θ² + 0.025 u_t²) d / 0.05 (all < 0), 10 % terminal.

Kernels:

* ``gauss``: ours = ``mt_fqi._fit_gauss`` (what ``fit`` calls), jitted, **float32**, compile time
  apart, one warm-up, median of 5 runs, each ended by ``block_until_ready``.
* ``tree``: ours = ``mt_fqi.fit(..., kernel="tree")`` with M = 80 trees, n_min = 7: a host loop,
  scikit-learn refits every M_opt steps (10 refits × 6 templates per iteration), the steps between
  refits jitted; float32; median of 5 runs after one warm-up (``compile_s`` = the first call − the
  median). ``refit_s`` is the median time of one ``mt_fqi._refit_forests`` call (6 forests fit +
  exported: the host round trip of one refit), ``refit_fraction`` = 10 ``refit_s`` / ``ours_s``.

Peer: :class:`Reference`, the same iteration written in NumPy **float64** + scikit-learn (what a
researcher writes), formula for formula from the ``mt_fqi`` module docstring, with OpenBLAS
limited to **one thread** (threadpoolctl, as ``vip``'s peer: on the shared 2-core host two
threads made small BLAS calls much slower; ``blas_threads`` records the pools); scikit-learn with
``n_jobs=None`` (one thread), as ours. Per template a list of its (valid) rows; coordinates
x = √D_p (s − s̄_p); the dense Gaussian kernel exp(−|x_i − x_j|²) (``scipy.spatial.distance.cdist``)
stored per template, or, for the tree kernel, ``ExtraTreesRegressor`` (same hyper-parameters and
seeds as ``mt_fqi``) and the leaf co-occurrence kernel (1/M) Σ_k [λ_k(s_i) = λ_k(s_j)] from
``apply`` as a dense N × N matrix (a sparse one-hot product, densified); queries (the successors
of the bootstrap) in blocks of 2048 rows. The local linear fits are moments Σ_j w_j u_j [1, x, x xᵀ,
y, x y] (one matrix product per block), expanded at the query, ridge λ Σ_j w_j u_j on the slopes
(I added where Σ_j w_j u_j = 0), ``numpy.linalg.solve``; the bound by the targets with w > 0.001,
else the target of the sample of largest weight (``mt_fqi``'s fallback; "nearest" only while
the weights do not underflow). The bootstrap evaluates V_q only for the
allowed pairs q ∈ A(p) (8 of the 36; ``mt_fqi`` computes all 36 and masks). The stored kernel is
reused for the V fits at the data states. Differences from ``mt_fqi`` that do not change the result
beyond rounding: no 10 ε (1 + |x_q|²) jitter of the moment shift (float64: ≤ 10⁻¹² of the ridge);
for the tree kernel the first iteration's bootstrap is skipped (V_0 ≡ 0, no trees yet;
``mt_fqi`` evaluates it with single-leaf trees) — both favour the peer.

Peer times: ``peer_s`` is the **measured** whole iteration (median of 5) up to 10³ decisions
(``peer_measured``), above that **extrapolated** from two measured parts (medians of 5, no
warm-up: NumPy has no compilation):

* ``peer_reduced_s``: the whole iteration with 1 step per V re-estimation instead of 100 (all
  of the iteration's other work: kernels, bootstrap, targets, the 11 V fits, the 10 tree refits,
  the μ fit; n_chunks = 10 steps);
* ``peer_block_s``: ``peer_block_steps`` steps (50; 10 above 2000 rows a template) of Eq. 7.9 on
  all 6 templates, ``peer_step_s`` = per step;
* ``peer_extrapolated_s`` = ``peer_reduced_s`` + (N_opt − 10) ``peer_step_s`` (the steps' cost
  does not depend on u). At 10³ decisions both are recorded: the measured whole iteration checks
  the model (``peer_model_error`` = extrapolated / measured − 1).

``ratio`` = ``peer_s`` / ``ours_s``; the issue's target: ≥ 20 on the 2-core CPU for the Gaussian
kernel. ``kernel_gb_per_s`` (Gaussian) = the bytes of the P dense N × N float32 kernels that the
1000 steps stream (2 products a step) / ``ours_s``: the memory-bandwidth bound of ours at large N.

Check rows (``check …``, both sides float64 inside ``jax.enable_x64``), per kernel: 60 decisions
(N = 10 a template), **L = 2 FQI iterations** (so the bootstrap with a non-zero V and the warm start
are compared too), N_opt = 20, M_opt = 10 (two re-estimations, for the tree kernel two refits an
iteration): max |Δ| of Q̃, u, u_exp, V, μ between ours and the peer. N_opt = 20, not 1000: the step
rule divides by max_k |∂C/∂u_k|, so differences at the rounding level grow over 1000 steps (and
where a u_i sits at a clip boundary they may flip); the benchmark stops if a difference exceeds
:data:`CHECK_TOLERANCE` (relative to max |Q̃| for Q̃, V, μ; absolute for u). The Gaussian check row
also records the differences after N_opt = 1000 steps (``check_full_*``, not asserted). Tree
kernel: the peer's refits regress the targets that ours handed to scikit-learn (recorded by
wrapping ``tree_kernels.fit_forest``; an oracle, as ``vip``'s autodiff gradient), because the
trees fit on V are not a continuous function of V: where the upper bound gives several samples the
same target, a node's impurity is rounding noise (±10⁻¹² here), and which of two splits of equal
improvement sklearn keeps — or whether it splits at all — is decided by the last bits (seen during development: one
tree of 480 differed for targets 10⁻¹¹ apart, and Q̃ then by 2·10⁻³ of its scale after L = 2).
``check_own_*`` are the differences with the peer's own targets (not asserted) and
``check_refit_target_diff`` the largest difference of those targets. The row's times are both
sides in float64 at that size.

Tree rows only up to 10⁴ decisions (:data:`TREE_MAX_DECISIONS`): at 5·10⁴ one iteration is 60
scikit-learn fits of 8334 samples × 80 trees on either side (the same host work for both; minutes per
run, 6 runs ours and 5 + 5 peer parts would not fit a device call).

Runs unchanged on a GPU (``JAX_PLATFORMS`` unset): ours there, the peer on the host CPU
(``bash scripts/gpu_bench.sh mt-fqi@1000,10000:580 mt-fqi@50000:580``: at 5·10⁴ the peer's parts
alone took 5.5 min on the 2-core CPU host — a reduced iteration 56 s, 10 steps 9.2 s, so 16 min a
whole iteration). ``--quick``: 10³ decisions only (and the check rows); ``--sizes``: the decision
totals.

**GPU rows at 10⁴ and 5·10⁴ decisions: not measured** (the device was refused or its budget spent
in 2026-12-23/24's sessions); ``MPJAX_COMMIT=<sha> bash scripts/gpu_bench.sh mt-fqi@10000:580
mt-fqi@50000:580`` fills them. The CPU's Gaussian rows miss the issue's ≥ 20× target (4.3× at 10³,
7.5× at 10⁴ decisions).
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
from scipy import sparse
from scipy.spatial.distance import cdist

from mpjax.host.bench import Benchmark, Timing, register, row, time_jax, time_python
from mpjax.primitives import motion_templates as mt
from mpjax.value import fqi, mt_fqi

SIZES = (1000, 10_000, 50_000)
QUICK_SIZES = (1000,)
N_OPT, M_OPT = 1000, 100
N_TREES, N_MIN = 80, 7
MEASURED_PEER_MAX = 1000  # decisions up to which the whole peer iteration is also measured
TREE_MAX_DECISIONS = 10_000  # tree rows up to this size (module docstring)
BLOCK_STEPS, BLOCK_STEPS_LARGE, LARGE_CAPACITY = 50, 10, 2000
CHUNK = 2048  # peer query block (rows)
CHECK_DECISIONS, CHECK_N_FQI, CHECK_N_OPT, CHECK_M_OPT = 60, 2, 20, 10
CHECK_TOLERANCE = 1e-9
# The tree kernel's refits regress V, whose upper bound gives many samples the same value: node
# impurities are then rounding noise and a split can move on the last bits (a change of summation
# order moved the check from 1e-13 to 7e-9): its band is wider.
CHECK_TOLERANCE_TREE = 1e-7
_TINY = np.finfo(np.float64).tiny


def capacity(decisions: int, n_templates: int = 6) -> int:
    """N = ⌈decisions / P⌉ rows a template."""
    return math.ceil(decisions / n_templates)


def library() -> mt.TemplateLibrary:
    return mt.torque_templates()


def swingup_params(dtype=jnp.float32) -> mt_fqi.Params:
    from tasks.experiments.mt_rl import SWINGUP  # the reproduction's constants

    return SWINGUP.params(dtype=dtype)


def problem_config(
    cap: int, kernel: str, n_fqi: int = 1, n_opt: int = N_OPT, m_opt: int = M_OPT, n_trees: int = N_TREES
) -> mt_fqi.Config:
    return mt_fqi.Config(
        capacity=cap, n_fqi=n_fqi, n_opt=n_opt, m_opt=m_opt, kernel=kernel, n_trees=n_trees, n_min=N_MIN
    )


def synthetic_data(cap: int, params: mt_fqi.Params, seed: int = 0, dtype=np.float32) -> fqi.Transitions:
    """P full buffers of ``cap`` template executions (module docstring)."""
    rng = np.random.default_rng(seed)
    low, high, mask = (np.asarray(getattr(params, k), np.float64) for k in ("low", "high", "mask"))
    p_, w_ = low.shape
    shape = (p_, cap)
    theta = rng.uniform(-np.pi, np.pi, shape)
    theta_dot = rng.normal(0.0, 3.0, shape)
    torque = rng.uniform(-5.0, 5.0, shape)
    s = np.stack([theta, theta_dot, torque], axis=-1)
    s_next = np.stack(
        [theta + 0.5 * rng.standard_normal(shape), theta_dot + rng.standard_normal(shape), rng.uniform(-5, 5, shape)],
        axis=-1,
    )
    a = mask[:, None, :] * (low[:, None, :] + (high - low)[:, None, :] * rng.uniform(size=(p_, cap, w_)))
    duration = rng.uniform(0.1, 1.0, shape)
    r = -(theta**2 + 0.025 * torque**2) * duration / 0.05

    def c(x):
        return jnp.asarray(np.asarray(x, dtype))

    return fqi.Transitions(
        s=c(s),
        a=c(a),
        r=c(r),
        s_next=c(s_next),
        duration=c(duration),
        terminal=jnp.asarray(rng.uniform(size=shape) < 0.1),
        valid=jnp.ones(shape, bool),
        stamp=jnp.broadcast_to(jnp.arange(cap, dtype=jnp.int32), shape),
    )


# ---------------------------------------------------------------------------------------------
# The reference: one mt_fqi.fit in NumPy float64 + scikit-learn


@dataclasses.dataclass
class _Template:
    """One template's rows (valid only) and its current estimates."""

    s: np.ndarray
    a: np.ndarray
    r: np.ndarray
    s_next: np.ndarray
    duration: np.ndarray
    terminal: np.ndarray
    sqrt_metric: np.ndarray
    centre: np.ndarray
    x: np.ndarray
    kernel: np.ndarray | None = None  # (N, N) dense
    forest: object = None  # tree kernel: the fitted ExtraTreesRegressor
    onehot: object = None  # (N, Σ nodes) sparse leaf indicator of the data
    offsets: np.ndarray | None = None  # first node of each tree in the one-hot columns
    q: np.ndarray | None = None  # Q̃ (N,)
    u: np.ndarray | None = None  # (N, 2) [u, u_exp]
    v: np.ndarray | None = None
    action_mean: np.ndarray | None = None

    def coords(self, s: np.ndarray) -> np.ndarray:
        return (s - self.centre) * self.sqrt_metric


class Reference:
    """SMDP-FQI with optimized LAWER (``mt_fqi.fit``) in NumPy float64 + scikit-learn (module docstring).

    Args:
      config: ``mt_fqi.Config`` (its kernel, n_fqi, n_opt, m_opt, n_trees, n_min, step,
        bound_threshold are read; ``ridge_form`` must be "relative").
      params: ``mt_fqi.Params``.
      lib: the template library (allowed sets).
      data: stacked ``fqi.Transitions`` (P, N, …).
      seed: the trees' seed (``mt_fqi.fit``'s).
      steps_per_chunk: steps between V re-estimations (default M_OPT; 1 for the reduced
        iteration of the timing model).
      refit_targets: None, or {seed: y} the targets that ``mt_fqi`` gave each of its tree refits (the
        check's oracle, :func:`recorded_refits`): the peer's refit of that seed regresses them
        instead of its own V (the formulas apart from sklearn's sensitivity to rounding).
    """

    def __init__(
        self, config, params, lib, data, seed: int = 0, steps_per_chunk: int | None = None, refit_targets=None
    ):
        if config.ridge_form != "relative":
            raise ValueError("the reference implements ridge_form='relative' only")
        self.cfg = config
        self.seed = seed
        self.refit_targets = refit_targets
        self.refit_target_diff = 0.0  # max |own − oracle| over the refit targets (with an oracle)
        self.steps_per_chunk = config.m_opt if steps_per_chunk is None else steps_per_chunk
        f = {f.name: np.asarray(getattr(params, f.name), np.float64) for f in dataclasses.fields(params)}
        self.beta, self.lam, self.ridge = float(f["beta"]), float(f["lam"]), float(f["ridge"])
        self.eta_exp, self.mean_prior = float(f["eta_exp"]), float(f["mean_prior"])
        self.etas = np.array([1.0, self.eta_exp])
        self.init_mean = f["init_mean"]
        self.allowed = np.asarray(lib.allowed, bool)[1:]  # [p, q]: q ∈ A after p
        self.metric = f["state_metric"]
        self.data = {
            k: np.asarray(getattr(data, k)) for k in ("s", "a", "r", "s_next", "duration", "terminal", "valid")
        }

    # -- set-up ---------------------------------------------------------------------------
    def _templates(self) -> list[_Template]:
        d, out = self.data, []
        for p in range(self.metric.shape[0]):
            keep = d["valid"][p].astype(bool)
            s = d["s"][p][keep].astype(np.float64)
            centre = s.mean(axis=0)
            sqrt_metric = np.sqrt(self.metric[p])
            out.append(
                _Template(
                    s=s,
                    a=d["a"][p][keep].astype(np.float64),
                    r=d["r"][p][keep].astype(np.float64),
                    s_next=d["s_next"][p][keep].astype(np.float64),
                    duration=d["duration"][p][keep].astype(np.float64),
                    terminal=d["terminal"][p][keep].astype(bool),
                    sqrt_metric=sqrt_metric,
                    centre=centre,
                    x=(s - centre) * sqrt_metric,
                )
            )
        for t in out:
            n = len(t.r)
            t.q, t.u, t.v = np.zeros(n), np.zeros((n, 2)), np.zeros(n)
        return out

    # -- kernels --------------------------------------------------------------------------
    def _refit(self, t: _Template, y: np.ndarray, seed: int) -> None:
        """Grow the trees x → y (sklearn) and the dense leaf co-occurrence kernel of the data."""
        from sklearn.ensemble import ExtraTreesRegressor

        if self.refit_targets is not None:
            oracle = self.refit_targets[seed]
            self.refit_target_diff = max(self.refit_target_diff, float(np.max(np.abs(oracle - y))))
            y = oracle
        forest = ExtraTreesRegressor(
            n_estimators=self.cfg.n_trees,
            min_samples_split=max(self.cfg.n_min, 2),
            max_features=None,
            bootstrap=False,
            random_state=seed,
        ).fit(t.x, y)
        counts = np.array([e.tree_.node_count for e in forest.estimators_])
        t.forest, t.offsets = forest, np.concatenate([[0], np.cumsum(counts)[:-1]])
        t.onehot = self._onehot(t, t.x)
        t.kernel = (t.onehot @ t.onehot.T).toarray() / self.cfg.n_trees

    def _onehot(self, t: _Template, xq: np.ndarray):
        leaves = t.forest.apply(xq) + t.offsets[None, :]  # (Q, M)
        q, m = leaves.shape
        cols = int(t.offsets[-1] + t.forest.estimators_[-1].tree_.node_count)
        rows = np.repeat(np.arange(q), m)
        return sparse.csr_matrix((np.ones(q * m), (rows, leaves.reshape(-1))), shape=(q, cols))

    def _weights(self, t: _Template, xq: np.ndarray) -> np.ndarray:
        """(Q, N) kernel weights w_j(x_q) of template t at query coordinates xq."""
        if self.cfg.kernel == "gauss":
            return np.exp(-cdist(xq, t.x, "sqeuclidean"))
        return (self._onehot(t, xq) @ t.onehot.T).toarray() / self.cfg.n_trees

    # -- local fits -----------------------------------------------------------------------
    def _fit(self, t: _Template, xq: np.ndarray, y: np.ndarray, u: np.ndarray, weights: np.ndarray | None = None):
        """The u-weighted local linear fit of y (N, k) at xq (Q, d): (prediction (Q, k), Σ_j w_j u_j (Q,),
        max of y[:, 0] over w_j > threshold (Q,), the largest-weight sample's y[:, 0] (Q,))."""
        x = t.x
        n, d = x.shape
        k = y.shape[1]
        cols = u[:, None] * np.concatenate(
            [
                np.ones((n, 1)),
                x,
                (x[:, :, None] * x[:, None, :]).reshape(n, d * d),
                y,
                (x[:, :, None] * y[:, None, :]).reshape(n, d * k),
            ],
            axis=1,
        )
        m, near, nearest = [], [], []
        for start in range(0, len(xq), CHUNK):
            w = weights[start : start + CHUNK] if weights is not None else self._weights(t, xq[start : start + CHUNK])
            m.append(w @ cols)
            near.append(np.max(np.where(w > self.cfg.bound_threshold, y[None, :, 0], -np.inf), axis=1))
            nearest.append(y[np.argmax(w, axis=1), 0])
        m, near, nearest = np.concatenate(m), np.concatenate(near), np.concatenate(nearest)
        o = 1 + d + d * d
        s0, s1, s2 = m[:, 0], m[:, 1 : 1 + d], m[:, 1 + d : o].reshape(-1, d, d)
        sy, sxy = m[:, o : o + k], m[:, o + k :].reshape(-1, d, k)
        # expanded at the query: z_j = [1, x_j − x_q]
        a = np.empty((len(xq), d + 1, d + 1))
        a[:, 0, 0] = s0
        a[:, 0, 1:] = a[:, 1:, 0] = s1 - s0[:, None] * xq
        a[:, 1:, 1:] = (
            s2
            - s1[:, :, None] * xq[:, None, :]
            - xq[:, :, None] * s1[:, None, :]
            + s0[:, None, None] * xq[:, :, None] * xq[:, None, :]
        )
        b = np.concatenate([sy[:, None, :], sxy - xq[:, :, None] * sy[:, None, :]], axis=1)
        a[:, 1:, 1:] += self.ridge * s0[:, None, None] * np.eye(d)  # ridge relative to Σ_j w_j u_j, slopes only
        a += (s0 <= 0.0)[:, None, None] * np.eye(d + 1)  # no weight at all: β = 0
        beta = np.linalg.solve(a, b)
        return beta[:, 0, :], s0, near, nearest

    def value(self, t: _Template, xq: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
        """V(x_q) of template t (its Q̃ and u[:, 0]), bounded above by the nearby targets (§7.3)."""
        if len(t.q) == 0:
            return np.zeros(len(xq))
        pred, _, near, nearest = self._fit(t, xq, t.q[:, None], t.u[:, 0], weights)
        v = np.minimum(pred[:, 0], np.where(near > -np.inf, near, nearest))
        return np.where(np.isfinite(v), v, np.min(t.q))

    # -- one FQI iteration ----------------------------------------------------------------
    def _targets(self, ts: list[_Template]) -> list[np.ndarray]:
        """Q̃ of Eq. 7.4 for every template: r + e^{−βd}(1 − e) max_{q ∈ A(p)} V_q(s'), worst for non-finite."""
        out = []
        for p, t in enumerate(ts):
            boot = np.full(len(t.r), -np.inf)
            for q in np.flatnonzero(self.allowed[p]):
                tq = ts[q]
                if self.cfg.kernel == "tree" and tq.forest is None:  # V_0 ≡ 0 (no trees yet)
                    vq = np.zeros(len(t.r))
                else:
                    vq = self.value(tq, tq.coords(t.s_next))
                boot = np.maximum(boot, vq)
            cont = np.where(t.terminal | ~np.isfinite(boot), 0.0, np.exp(-self.beta * t.duration) * boot)
            y = t.r + cont
            finite = np.isfinite(y)
            out.append(np.where(finite, y, np.min(y[finite]) if finite.any() else 0.0))
        return out

    def _initial_u(self, t: _Template) -> np.ndarray:
        rho = np.maximum(t.kernel.sum(axis=1), _TINY)
        return np.clip(np.stack([1.0 / rho, self.eta_exp / rho], axis=1), 0.0, 1.0)

    def steps(self, t: _Template, q: np.ndarray, v: np.ndarray, u: np.ndarray, n: int) -> np.ndarray:
        """n steps of §7.6 (Eq. 7.9, largest change ``step``, clipped to [0, 1]) on both columns of u."""
        w = t.kernel
        rho = np.maximum(w.sum(axis=1), _TINY)[:, None]
        z = max(np.mean(np.abs(q)), _TINY)
        adv = ((q - v) / z)[:, None]
        for _ in range(n):
            err = (w @ u - self.etas[None, :]) / rho
            g = adv - 2.0 * self.lam * (w @ err)  # Σ_i w_ik err_i (w symmetric)
            top = np.max(np.abs(g), axis=0)
            alpha = np.where(top > 0, self.cfg.step / np.maximum(top, _TINY), 0.0)
            u = np.clip(u + alpha[None, :] * g, 0.0, 1.0)
        return u

    def _finish(self, t: _Template, mu0: np.ndarray) -> None:
        """μ_p(s_i) = (S μ̂ + α_μ μ⁰)/(S + α_μ) from the u-weighted local linear fit of the parameters."""
        pred, total, _, _ = self._fit(t, t.x, t.a, t.u[:, 0], t.kernel)
        t.action_mean = (total[:, None] * pred + self.mean_prior * mu0[None, :]) / (total[:, None] + self.mean_prior)

    def fit(self) -> list[_Template]:
        """L FQI iterations from V_0 = 0 (``mt_fqi.fit``); returns the templates with q, u, v, action_mean."""
        cfg, ts = self.cfg, self._templates()
        if cfg.kernel == "gauss":
            for t in ts:
                t.kernel = np.exp(-cdist(t.x, t.x, "sqeuclidean"))
        n_chunks = cfg.n_opt // cfg.m_opt
        for k in range(cfg.n_fqi):
            targets = self._targets(ts)
            for p, (t, q) in enumerate(zip(ts, targets, strict=True)):
                if cfg.kernel == "gauss":
                    u = self._initial_u(t) if k == 0 else t.u
                    t.q = q
                    for _ in range(n_chunks):
                        t.u = u
                        u = self.steps(t, q, self.value(t, t.x, t.kernel), u, self.steps_per_chunk)
                    t.u = u
                    t.v = self.value(t, t.x, t.kernel)
                    continue
                if k == 0:  # V_0 = 0 is constant: the first trees regress the first targets
                    self._refit(t, q, self.seed + p)
                    u = self._initial_u(t)
                else:
                    u = t.u
                t.q, t.u = q, u
                v = self.value(t, t.x, t.kernel)
                for c in range(n_chunks):
                    if c > 0 or k > 0:  # re-fit the trees on the current V
                        self._refit(t, v, self.seed + 7919 * (k * n_chunks + c) + p)
                        v = self.value(t, t.x, t.kernel)
                    t.u = self.steps(t, q, v, t.u, self.steps_per_chunk)
                    v = self.value(t, t.x, t.kernel)
                t.v = v
        for p, t in enumerate(ts):
            self._finish(t, self.init_mean[p])
        return ts

    def step_block(self, n: int) -> Callable:
        """A callable running n steps on every template (a state after the targets and kernels of one
        iteration's start): the per-step cost of the timing model."""
        ts = self._templates()
        targets = self._targets(ts)
        for p, (t, q) in enumerate(zip(ts, targets, strict=True)):
            if self.cfg.kernel == "gauss":
                t.kernel = np.exp(-cdist(t.x, t.x, "sqeuclidean"))
            else:
                self._refit(t, q, self.seed + p)
            t.q, t.u = q, self._initial_u(t)

        def block():
            for t in ts:
                self.steps(t, t.q, t.v, t.u, n)

        return block


def _as_model(ts: list[_Template]) -> dict[str, np.ndarray]:
    return {
        "q": np.stack([t.q for t in ts]),
        "u": np.stack([t.u[:, 0] for t in ts]),
        "u_exp": np.stack([t.u[:, 1] for t in ts]),
        "v": np.stack([t.v for t in ts]),
        "action_mean": np.stack([t.action_mean for t in ts]),
    }


# ---------------------------------------------------------------------------------------------
# Check rows: ours vs the reference, both float64


@contextlib.contextmanager
def recorded_refits():
    """Record the targets of every tree refit of ``mt_fqi`` ({seed: y (valid rows, float64)})."""
    from mpjax.value import tree_kernels

    original, record = tree_kernels.fit_forest, {}

    def fit_forest(x, y, valid, *, seed, **kw):
        record[int(seed)] = np.asarray(y, np.float64)[np.asarray(valid, bool)]
        return original(x, y, valid, seed=seed, **kw)

    tree_kernels.fit_forest = fit_forest
    try:
        yield record
    finally:
        tree_kernels.fit_forest = original


MODEL_KEYS = ("q", "u", "u_exp", "v", "action_mean")


def _diffs(ours, ref: dict[str, np.ndarray]) -> dict[str, float]:
    """max |Δ| of the model's arrays (Q̃, V, μ relative to max |Q̃|; u, u_exp absolute)."""
    scale = max(float(np.max(np.abs(np.asarray(ours.q)))), 1.0)
    out = {}
    for k in MODEL_KEYS:
        d = float(np.max(np.abs(np.asarray(getattr(ours, k)) - ref[k])))
        out[k] = d if k in ("u", "u_exp") else d / scale
    out["q_scale"] = scale
    return out


def compare(
    kernel: str,
    decisions: int = CHECK_DECISIONS,
    n_fqi: int = CHECK_N_FQI,
    n_opt: int = CHECK_N_OPT,
    m_opt: int = CHECK_M_OPT,
    n_trees: int = N_TREES,
    seed: int = 1,
    full_steps: bool = False,
    own: bool = True,
) -> dict:
    """Ours (``mt_fqi.fit``) vs :class:`Reference`, both float64 (module docstring, check rows).

    Returns:
      dict: ``diff`` {key: max |Δ|} (Q̃, V, μ relative to max |Q̃|, u absolute); for the tree kernel the
      reference's refits regress ours' targets (oracle), with ``own`` ``own_diff`` the same with the
      reference's own targets; ``refit_target_diff`` max |Δ| of those targets; with ``full_steps`` (Gaussian)
      ``full_diff`` after N_opt = 1000 steps (one iteration); ``run_ours``, ``run_peer`` (callables
      of the compared fits, to time); ``capacity``.
    """
    with jax.enable_x64(True), _one_blas_thread():
        params = swingup_params(jnp.float64)
        cap = capacity(decisions)
        data = synthetic_data(cap, params, seed, np.float64)
        lib = library()
        config = problem_config(cap, kernel, n_fqi=n_fqi, n_opt=n_opt, m_opt=m_opt, n_trees=n_trees)
        with recorded_refits() as refits:
            ours = jax.block_until_ready(mt_fqi.fit(config, params, lib, data))
        out = {"capacity": cap, "kernel": kernel, "n_fqi": n_fqi, "n_opt": n_opt, "m_opt": m_opt}
        oracle = dict(refits) if kernel == "tree" else None
        ref = Reference(config, params, lib, data, refit_targets=oracle)
        out["diff"] = _diffs(ours, _as_model(ref.fit()))
        if kernel == "tree":
            out["refit_target_diff"] = ref.refit_target_diff
            if own:
                out["own_diff"] = _diffs(ours, _as_model(Reference(config, params, lib, data).fit()))
        if full_steps:
            full = problem_config(cap, kernel)
            ours_full = mt_fqi.fit(full, params, lib, data)
            out["full_diff"] = _diffs(ours_full, _as_model(Reference(full, params, lib, data).fit()))
        out["run_ours"] = lambda: jax.block_until_ready(mt_fqi.fit(config, params, lib, data))
        out["run_peer"] = lambda: Reference(config, params, lib, data, refit_targets=oracle).fit()
    return out


def _check_rows() -> list[dict]:
    rows = []
    for kernel in ("gauss", "tree"):
        c = compare(kernel, full_steps=kernel == "gauss")
        worst = max(c["diff"].get(k) for k in MODEL_KEYS)
        tolerance = CHECK_TOLERANCE_TREE if kernel == "tree" else CHECK_TOLERANCE
        if not worst <= tolerance:
            raise AssertionError(
                f"the reference does not compute mt_fqi.fit (kernel={kernel}, {CHECK_DECISIONS} decisions, "
                f"L={CHECK_N_FQI}, N_opt={CHECK_N_OPT}): max difference {worst:.3g} > {tolerance:g} ({c['diff']})"
            )
        with jax.enable_x64(True), _one_blas_thread():
            ours_t = time_python(c["run_ours"], warmup=1)  # compiled by the compared fit already
            ours_t = Timing(0.0, ours_t.times_s)
            peer_t = time_python(c["run_peer"], warmup=0)
        d = c["diff"]
        text = ", ".join(f"{k} {d[k]:.1e}" for k in MODEL_KEYS)
        extra = {f"check_{k}": v for k, v in d.items()}
        note = ""
        if kernel == "tree":
            note = (
                f"; the peer's refits regress ours' targets (its own differ by {c['refit_target_diff']:.1e}; "
                f"with them: max Δ {max(c['own_diff'][k] for k in MODEL_KEYS):.1e})"
            )
            extra.update({f"check_own_{k}": v for k, v in c["own_diff"].items()})
            extra["check_refit_target_diff"] = c["refit_target_diff"]
        if "full_diff" in c:
            note = f"; after N_opt=1000 (L=1): max Δ {max(c['full_diff'][k] for k in MODEL_KEYS):.1e}"
            extra.update({f"check_full_{k}": v for k, v in c["full_diff"].items()})
        rows.append(
            row(
                f"check {kernel} {CHECK_DECISIONS} decisions (N={c['capacity']}), L={CHECK_N_FQI}, "
                f"N_opt={CHECK_N_OPT}, M_opt={CHECK_M_OPT}, float64: max Δ vs the peer (Q̃, V, μ rel. to "
                f"max |Q̃| = {d['q_scale']:.3g}; u abs.): {text}{note}",
                ours_t,
                "NumPy/scikit-learn float64 reference (whole fit measured)",
                peer_t.median_s,
                kernel=kernel,
                decisions=CHECK_DECISIONS,
                capacity=c["capacity"],
                dtype="float64",
                check_tolerance=CHECK_TOLERANCE_TREE if kernel == "tree" else CHECK_TOLERANCE,
                **extra,
            )
        )
    return rows


# ---------------------------------------------------------------------------------------------
# Timing rows


def _blas_threads() -> str | None:
    try:
        import threadpoolctl
    except ImportError:
        return None
    return ", ".join(f"{p['internal_api']}:{p['num_threads']}" for p in threadpoolctl.threadpool_info()) or None


def _one_blas_thread() -> contextlib.AbstractContextManager:
    """OpenBLAS limited to one thread for the peer (module docstring), where threadpoolctl exists."""
    try:
        import threadpoolctl
    except ImportError:
        return contextlib.nullcontext()
    return threadpoolctl.threadpool_limits(1, user_api="blas")


def _peer_parts(config, params, lib, data, measure_whole: bool) -> dict:
    """The peer's time (module docstring: measured whole iteration and/or the extrapolation)."""
    cap = config.capacity
    reduced = time_python(lambda: Reference(config, params, lib, data, steps_per_chunk=1).fit(), warmup=0)
    steps = BLOCK_STEPS if cap <= LARGE_CAPACITY else BLOCK_STEPS_LARGE
    block_fn = Reference(config, params, lib, data).step_block(steps)
    block = time_python(block_fn, warmup=0)
    step_s = block.median_s / steps
    out = dict(
        peer_reduced_s=reduced.median_s,
        peer_block_s=block.median_s,
        peer_block_steps=steps,
        peer_step_s=step_s,
        peer_extrapolated_s=reduced.median_s + (config.n_opt - config.n_chunks) * step_s,
        peer_measured=measure_whole,
    )
    out["peer_s"] = out["peer_extrapolated_s"]
    if measure_whole:
        whole = time_python(lambda: Reference(config, params, lib, data).fit(), warmup=0)
        out.update(peer_s=whole.median_s, peer_runs_s=list(whole.times_s))
        out["peer_model_error"] = out["peer_extrapolated_s"] / whole.median_s - 1.0
    return out


def _time_ours_tree(config, params, lib, data) -> tuple[Timing, dict]:
    t0 = time.perf_counter()
    jax.block_until_ready(mt_fqi.fit(config, params, lib, data))
    first = time.perf_counter() - t0
    runs = time_python(lambda: jax.block_until_ready(mt_fqi.fit(config, params, lib, data)), warmup=0)
    model = mt_fqi.empty_model(config, params, data)
    model = dataclasses.replace(model, centre=mt_fqi._centres(data))
    refit = time_python(lambda: jax.block_until_ready(mt_fqi._refit_forests(config, params, model, data.r, 0)))
    extra = dict(
        refit_s=refit.median_s,
        refits_per_iteration=config.n_chunks,
        refit_fraction=config.n_chunks * refit.median_s / runs.median_s,
    )
    return Timing(max(first - runs.median_s, 0.0), runs.times_s), extra


def _timing_rows(sizes: tuple[int, ...]) -> list[dict]:
    rows = []
    lib = library()
    params = swingup_params(jnp.float32)
    for decisions in sizes:
        cap = capacity(decisions, lib.n_templates)
        data = synthetic_data(cap, params, seed=decisions)
        for kernel in ("gauss", "tree") if decisions <= TREE_MAX_DECISIONS else ("gauss",):
            config = problem_config(cap, kernel)
            if kernel == "gauss":
                ours = time_jax(lambda p, d, config=config: mt_fqi._fit_gauss(config, p, lib, d), params, data)
                kernel_bytes = 2 * config.n_opt * lib.n_templates * cap * cap * 4
                extra = dict(kernel_bytes_streamed=kernel_bytes, kernel_gb_per_s=kernel_bytes / ours.median_s / 1e9)
                ours_desc = "jitted mt_fqi._fit_gauss"
            else:
                ours, extra = _time_ours_tree(config, params, lib, data)
                ours_desc = "mt_fqi.fit (host loop: sklearn refits + jitted steps)"
            parts = _peer_parts(config, params, lib, data, decisions <= MEASURED_PEER_MAX)
            how = "measured" if parts["peer_measured"] else "extrapolated from measured parts"
            rows.append(
                row(
                    f"{kernel} {decisions} decisions (P=6 × N={cap}), 1 FQI iteration, N_opt={config.n_opt}, "
                    f"M_opt={config.m_opt}"
                    + (f", M={N_TREES} trees, n_min={N_MIN}" if kernel == "tree" else "")
                    + ", float32",
                    ours,
                    f"NumPy/scikit-learn float64 reference (whole iteration {how})",
                    parts.pop("peer_s"),
                    kernel=kernel,
                    decisions=decisions,
                    capacity=cap,
                    rows=lib.n_templates * cap,
                    dtype="float32",
                    ours_what=ours_desc,
                    threads=(
                        f"ours: XLA {jax.devices()[0].platform} ({os.cpu_count()} host CPUs), sklearn n_jobs=None; "
                        "peer: OpenBLAS 1 thread, sklearn n_jobs=None"
                    ),
                    **extra,
                    **parts,
                )
            )
    return rows


def run(quick: bool, sizes: tuple[int, ...] | None = None) -> list[dict]:
    sizes = tuple(sizes) if sizes else QUICK_SIZES if quick else SIZES
    for n in sizes:
        if not isinstance(n, int | np.integer) or n < 6:
            raise ValueError(f"sizes={sizes!r}: every decision total must be an integer >= 6")
    t0 = time.perf_counter()
    load = os.getloadavg()[0]
    with _one_blas_thread():
        rows = _check_rows() + _timing_rows(sizes)
        threads = _blas_threads()
    for r in rows:
        r.setdefault("benchmark_wall_s", time.perf_counter() - t0)
        r.setdefault("blas_threads", threads)
        r.setdefault("load_average_1min", (load, os.getloadavg()[0]))
    return rows


register(
    Benchmark(
        name="mt-fqi",
        description="One SMDP-FQI iteration with optimized LAWER over the 6 swing-up motion templates (thesis Ch. 7, "
        "N_opt = 1000 steps of Eq. 7.9), Gaussian (jitted) and Extra-Trees (sklearn refits + jitted steps) "
        "kernels, float32, vs a NumPy/scikit-learn float64 reference, at 10³–5·10⁴ decisions.",
        run=run,
        notes=__doc__.split("\n\n", 1)[1].strip(),
    )
)
