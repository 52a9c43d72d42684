"""Benchmark ``regression``: exact GP evidence + posterior mean vs tinygp and SciPy, GP fit, one-point GP updates, LWR.

GP rows (``mpjax.regression.gp``). One call = condition on N points (build C, Cholesky with
the jitter ladder, α), the log marginal likelihood and the posterior mean at Q = 256 queries,
for N ∈ {100, 1000, 4000} × d ∈ {1, 6} × {float64, float32} (``--quick``: N ∈ {100, 300}).
Hyperparameters σ_a² = 0.5625, ℓ = 1, σ_s² = 10⁻²; inputs uniform in [−3, 3]^d, targets
sin(Σx) plus noise. The capacity equals N (no padding). Peers, same work, same process:

* **tinygp** (``GaussianProcess(σ_a² · Linear(1/ℓ, ExpSquared()), X, diag=σ_s²)``,
  ``condition(y, X_test)`` → log probability and ``.loc``), jitted the same way and timed
  interleaved with ours; target ratio ≥ 1;
* **NumPy/SciPy** reference: kernel matrix by the BLAS norm expansion, ``scipy.linalg.cho_factor``
  / ``cho_solve``, the mean by a matrix–vector product; target ours ≤ 1.5× its time
  (ratio ≥ 0.67).

float64 rows run inside ``jax.enable_x64(True)`` (compile and runs), all JAX timing inside
``jax.default_matmul_precision("highest")``. Each row also records the largest deviation of
the peer's mean and log likelihood from ours (a check that the work is the same). Medians
of 21 runs for N ≤ 1000 (interleaved with tinygp), of 5 above.

Fit rows (``gp.fit``, float64): the hyperparameters σ_a², ℓ (ARD, d = 3) and σ_s² of a
fresh problem, fitted by maximising the log marginal likelihood from scikit-learn's default
start (σ_a² = 1, ℓ = 1, σ_s² = 1) within its default bounds [10⁻⁵, 10⁵] on each. Problem
(seed 0): N = 150 inputs uniform in [−2, 2]³, targets sin(1.3 x₁) cos(0.7 x₂) + 0.3 x₃ plus
N(0, 0.1²) noise; zero prior mean. Ours is one compiled call (``FitConfig()``: optax L-BFGS
with the zoom line search in a ``lax.while_loop``, stopped by scipy L-BFGS-B's default tests);
``compile_s`` is its compile time, ``ours_s`` the median run. Peers, timed interleaved with
ours (median of 5 each), each from the same start and bounds:

* **scikit-learn** ``GaussianProcessRegressor(ConstantKernel·RBF(ARD) + WhiteKernel,
  alpha=0, n_restarts_optimizer=0).fit`` (scipy L-BFGS-B on its analytic gradient);
* **tinygp + scipy**: the tinygp recipe — ``-GaussianProcess(...).log_probability(y)`` of the
  log-parameters, ``jax.jit(jax.value_and_grad(...))`` handed to
  ``scipy.optimize.minimize(method="L-BFGS-B", jac=True)``; ``peer_compile_s`` is the jit
  compile, ``peer_s`` the median minimisation.

Each row records the optimum log marginal likelihood that each side reaches (``ours_lml``,
``peer_lml``), their relative difference and ``same_optimum`` (≤ 10⁻⁶ relative), and the
iterations. Target ratio ≥ 1 (run time; compile apart).

Add rows: adding one point to a GP of capacity N_max = 1000 that holds 999 points, by the
rank-one Cholesky append (``gp.Config.update="rank_one"``, O(N²)) and by refactorisation
(``"refactor"``, O(N³)); ``ratio`` = refactor time / append time (> 1: the append is faster).

LWR rows come from :func:`benchmarks.regression_lwr.lwr_rows` when that module exists.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from mpjax.host.bench import Benchmark, Timing, register, row, time_interleaved, time_jax, time_python
from mpjax.regression import gp

SIZES = (100, 1000, 4000)
QUICK_SIZES = (100, 300)
DIMS = (1, 6)
QUERIES = 256
ADD_CAPACITY = 1000
QUICK_ADD_CAPACITY = 200
HYPER = dict(signal_var=0.5625, lengthscale=1.0, noise_var=1e-2)
FIT_N, FIT_D = 150, 3
FIT_BOUNDS = (1e-5, 1e5)  # scikit-learn's default hyperparameter bounds
FIT_INIT = dict(signal_var=1.0, lengthscale=1.0, noise_var=1.0)  # scikit-learn's default kernel parameters
FIT_REPEATS = 5
SAME_OPTIMUM_RTOL = 1e-6

# A fit peer: (run it → (optimum log ML, iterations or None), its name, its compile time)
_FitPeer = tuple[Callable[[], tuple[float, int | None]], str, float]


def _problem(n: int, d: int, dtype, seed: int = 0):
    rng = np.random.default_rng(seed)
    x = rng.uniform(-3.0, 3.0, size=(n, d))
    y = np.sin(x.sum(axis=1)) + 0.1 * rng.normal(size=n)
    xq = rng.uniform(-3.0, 3.0, size=(QUERIES, d))
    return x.astype(dtype), y.astype(dtype), xq.astype(dtype)


def _ours(n: int, d: int):
    config = gp.Config(n_dims=d, capacity=n)

    def fn(params, x, y, xq):
        state = gp.condition(config, params, x, y)
        return gp.log_marginal_likelihood(state), gp.predict(state, xq)[0]

    return fn


def _tinygp():
    try:
        import tinygp
    except ImportError:
        return None, None

    def fn(params, x, y, xq):
        kernel = params.signal_var * tinygp.transforms.Linear(1.0 / params.lengthscale, tinygp.kernels.ExpSquared())
        model = tinygp.GaussianProcess(kernel, x, diag=params.noise_var)
        log_prob, cond = model.condition(y, xq)
        return log_prob, cond.loc

    return fn, f"tinygp {tinygp.__version__} (jit)"


def _scipy(params, x, y, xq):
    """NumPy/SciPy reference for the same work; returns a closure and its name."""
    import scipy
    from scipy.linalg import cho_factor, cho_solve

    sv, nv = float(params.signal_var), float(params.noise_var)
    inv_ls = (1.0 / np.asarray(params.lengthscale)).astype(x.dtype)
    n = x.shape[0]

    def sqdist(a, b):
        return np.maximum((a * a).sum(1)[:, None] + (b * b).sum(1)[None, :] - 2.0 * (a @ b.T), 0.0)

    def fn():
        xs, qs = x * inv_ls, xq * inv_ls
        k = sv * np.exp(-0.5 * sqdist(xs, xs))
        k[np.diag_indices(n)] = sv + nv
        factor = cho_factor(k, lower=True, check_finite=False)
        alpha = cho_solve(factor, y, check_finite=False)
        lml = -0.5 * y @ alpha - np.log(np.diagonal(factor[0])).sum() - 0.5 * n * math.log(2 * math.pi)
        mean = (sv * np.exp(-0.5 * sqdist(qs, xs))) @ alpha
        return lml, mean

    return fn, f"numpy {np.__version__} + scipy {scipy.__version__} cho_factor/cho_solve"


def _repeats(n: int) -> int:
    # sub-millisecond cases on a small shared machine need more than 5 runs for a stable median
    return 21 if n <= 1000 else 5


def _x64(dtype):
    return jax.enable_x64(True) if dtype == np.float64 else contextlib.nullcontext()


def _deviation(ref, other) -> tuple[float, float]:
    lml_ref, mean_ref = (np.asarray(v, np.float64) for v in ref)
    lml, mean = (np.asarray(v, np.float64) for v in other)
    return float(abs(lml - lml_ref) / abs(lml_ref)), float(np.max(np.abs(mean - mean_ref)))


def _gp_rows(quick: bool, sizes) -> list[dict]:
    rows = []
    tiny_fn, tiny_name = _tinygp()
    for dtype in (np.float64, np.float32):
        dname = np.dtype(dtype).name
        with _x64(dtype), jax.default_matmul_precision("highest"):
            for d in DIMS:
                for n in sizes or (QUICK_SIZES if quick else SIZES):
                    x, y, xq = _problem(n, d, dtype)
                    params = gp.make_params(d, **HYPER, dtype=dtype)
                    args = (params, jnp.asarray(x), jnp.asarray(y), jnp.asarray(xq))
                    ours_fn = _ours(n, d)
                    cases = [(ours_fn, args)] + ([(tiny_fn, args)] if tiny_fn else [])
                    repeats = _repeats(n)
                    timings = time_interleaved(cases, repeats=repeats)
                    ours_out = jax.jit(ours_fn)(*args)
                    common = dict(n=n, d=d, dtype=dname, queries=QUERIES, work="condition + log ML + mean")
                    case = f"GP lml+mean N={n} d={d} {dname}"
                    if tiny_fn:
                        lml_dev, mean_dev = _deviation(ours_out, jax.jit(tiny_fn)(*args))
                        rows.append(
                            row(
                                case,
                                timings[0],
                                tiny_name,
                                timings[1].median_s,
                                peer_compile_s=timings[1].compile_s,
                                target_ratio=1.0,
                                peer_lml_rel_dev=lml_dev,
                                peer_mean_abs_dev=mean_dev,
                                **common,
                            )
                        )
                    sp_fn, sp_name = _scipy(params, x, y, xq)
                    lml_dev, mean_dev = _deviation(ours_out, sp_fn())
                    rows.append(
                        row(
                            case,
                            timings[0],
                            sp_name,
                            time_python(sp_fn, repeats=repeats).median_s,
                            target_ratio=1 / 1.5,
                            peer_lml_rel_dev=lml_dev,
                            peer_mean_abs_dev=mean_dev,
                            **common,
                        )
                    )
    return rows


def _fit_problem(seed: int = 0):
    rng = np.random.default_rng(seed)
    x = rng.uniform(-2.0, 2.0, size=(FIT_N, FIT_D))
    y = np.sin(1.3 * x[:, 0]) * np.cos(0.7 * x[:, 1]) + 0.3 * x[:, 2] + 0.1 * rng.normal(size=FIT_N)
    return x, y


def _sklearn_fit(x, y) -> _FitPeer:
    """scikit-learn's GP fit from its defaults (no iteration count: it does not report one)."""
    import sklearn
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

    def fn() -> tuple[float, int | None]:
        kernel = ConstantKernel(FIT_INIT["signal_var"], FIT_BOUNDS) * RBF(
            np.full(FIT_D, FIT_INIT["lengthscale"]), FIT_BOUNDS
        ) + WhiteKernel(FIT_INIT["noise_var"], FIT_BOUNDS)
        reg = GaussianProcessRegressor(kernel, alpha=0.0, n_restarts_optimizer=0).fit(x, y)
        return float(reg.log_marginal_likelihood_value_), None

    return fn, f"scikit-learn {sklearn.__version__} GaussianProcessRegressor.fit (L-BFGS-B)", 0.0


def _tinygp_fit(x, y) -> _FitPeer | None:
    """tinygp's recipe: a jitted value_and_grad of −log p handed to scipy's L-BFGS-B."""
    try:
        import tinygp
    except ImportError:
        return None
    import scipy.optimize

    def loss(theta):
        kernel = jnp.exp(theta[0]) * tinygp.transforms.Linear(
            jnp.exp(-theta[1 : 1 + FIT_D]), tinygp.kernels.ExpSquared()
        )
        return -tinygp.GaussianProcess(kernel, x, diag=jnp.exp(theta[-1])).log_probability(y)

    theta0 = np.log([FIT_INIT["signal_var"], *[FIT_INIT["lengthscale"]] * FIT_D, FIT_INIT["noise_var"]])
    t0 = time.perf_counter()
    value_and_grad = jax.jit(jax.value_and_grad(loss)).lower(jnp.asarray(theta0)).compile()
    compile_s = time.perf_counter() - t0

    def objective(theta):
        value, grad = value_and_grad(jnp.asarray(theta))
        return float(value), np.asarray(grad, np.float64)

    bounds = [tuple(np.log(FIT_BOUNDS))] * theta0.size

    def fn() -> tuple[float, int | None]:
        res = scipy.optimize.minimize(objective, theta0, jac=True, method="L-BFGS-B", bounds=bounds)
        return -float(res.fun), int(res.nit)

    return fn, f"tinygp {tinygp.__version__} + scipy {scipy.__version__} L-BFGS-B (jit value_and_grad)", compile_s


def _fit_rows(quick: bool) -> list[dict]:
    """The hyperparameter fit on a d = 3, N = 150 problem against scikit-learn and tinygp."""
    del quick  # one small problem: the same in both modes
    x, y = _fit_problem()
    with jax.enable_x64(True), jax.default_matmul_precision("highest"):
        config = gp.Config(n_dims=FIT_D, capacity=FIT_N)
        fit_config = gp.FitConfig(
            signal_var_bounds=FIT_BOUNDS, lengthscale_bounds=FIT_BOUNDS, noise_var_bounds=FIT_BOUNDS
        )
        state = gp.condition(config, gp.make_params(FIT_D, **FIT_INIT, dtype=np.float64), x, y)
        t0 = time.perf_counter()
        compiled = jax.jit(lambda s: gp.fit(config, fit_config, s)).lower(state).compile()
        compile_s = time.perf_counter() - t0
        fitted, metrics = jax.block_until_ready(compiled(state))
        peers = [_sklearn_fit(x, y)]
        tiny = _tinygp_fit(jnp.asarray(x), jnp.asarray(y))
        if tiny is not None:
            peers.append(tiny)
        peer_out = [fn() for fn, _, _ in peers]  # warm-up (and the optimum each reaches)
        ours_t: list[float] = []
        peer_t: list[list[float]] = [[] for _ in peers]
        for _ in range(FIT_REPEATS):  # interleaved: ours, then each peer, every round
            t0 = time.perf_counter()
            jax.block_until_ready(compiled(state))
            ours_t.append(time.perf_counter() - t0)
            for i, (fn, _, _) in enumerate(peers):
                t0 = time.perf_counter()
                fn()
                peer_t[i].append(time.perf_counter() - t0)
        ours = Timing(compile_s, tuple(ours_t))
        ours_lml = float(metrics["lml_best"])
        rows = []
        for (_, name, peer_compile_s), (peer_lml, peer_iters), times in zip(peers, peer_out, peer_t, strict=True):
            dev = abs(ours_lml - peer_lml) / abs(peer_lml)
            peer_timing = Timing(peer_compile_s, tuple(times))
            rows.append(
                row(
                    f"GP fit d={FIT_D} N={FIT_N} float64: L-BFGS (one compiled call)",
                    ours,
                    name,
                    peer_timing.median_s,
                    peer_compile_s=peer_compile_s,
                    target_ratio=1.0,
                    ours_lml=ours_lml,
                    peer_lml=peer_lml,
                    lml_rel_dev=dev,
                    same_optimum=bool(dev <= SAME_OPTIMUM_RTOL),
                    iterations=int(metrics["iterations"]),
                    converged=bool(metrics["converged"]),
                    peer_iterations=peer_iters,
                    lengthscale=np.asarray(fitted.params.lengthscale).tolist(),
                    signal_var=float(fitted.params.signal_var),
                    noise_var=float(fitted.params.noise_var),
                    n=FIT_N,
                    d=FIT_D,
                    dtype="float64",
                    work="fit σ_a², ℓ (ARD), σ_s² by max log ML",
                )
            )
    return rows


def _add_rows(quick: bool) -> list[dict]:
    cap = QUICK_ADD_CAPACITY if quick else ADD_CAPACITY
    rows = []
    for dtype in (np.float64, np.float32):
        dname = np.dtype(dtype).name
        with _x64(dtype), jax.default_matmul_precision("highest"):
            for d in DIMS:
                x, y, _ = _problem(cap, d, dtype, seed=1)
                params = gp.make_params(d, **HYPER, dtype=dtype)
                timings = {}
                for update in gp.UPDATES:
                    config = gp.Config(n_dims=d, capacity=cap, update=update)
                    state = gp.condition(config, params, x[:-1], y[:-1])
                    timings[update] = time_jax(
                        lambda s, xn, yn, config=config: gp.add(config, s, xn, yn),
                        state,
                        jnp.asarray(x[-1]),
                        jnp.asarray(y[-1]),
                        repeats=9,
                    )
                rows.append(
                    row(
                        f"GP add one point N_max={cap} (n={cap - 1}) d={d} {dname}: rank-one append",
                        timings["rank_one"],
                        "refactorisation (ours, update='refactor')",
                        timings["refactor"].median_s,
                        peer_compile_s=timings["refactor"].compile_s,
                        n=cap,
                        d=d,
                        dtype=dname,
                        faster="rank_one"
                        if timings["rank_one"].median_s < timings["refactor"].median_s
                        else "refactor",
                    )
                )
    return rows


def run(quick: bool, sizes: tuple[int, ...] | None = None) -> list[dict]:
    t0 = time.perf_counter()
    rows = _gp_rows(quick, sizes)
    rows += _fit_rows(quick)
    rows += _add_rows(quick)
    try:  # the LWR half lives in its own module (written separately)
        from benchmarks.regression_lwr import lwr_rows
    except ImportError as err:
        if getattr(err, "name", None) != "benchmarks.regression_lwr":
            raise
        lwr_rows = None
    if lwr_rows is not None:
        rows += lwr_rows(quick)
    for r in rows:
        r.setdefault("benchmark_wall_s", time.perf_counter() - t0)
    return rows


register(
    Benchmark(
        name="regression",
        description="Exact GP log marginal likelihood + posterior mean vs tinygp and SciPy cho_factor; "
        "GP hyperparameter fit vs scikit-learn and tinygp + scipy; "
        "rank-one GP append vs refactorisation; LWR queries vs a NumPy reference.",
        run=run,
        notes=__doc__.split("\n\n", 1)[1].strip(),
    )
)
