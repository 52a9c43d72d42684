"""Benchmark ``regression``: exact GP evidence + posterior mean vs tinygp and SciPy, one-point GP updates, LWR.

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

Add rows: adding one point to a GP of capacity N_max = 1000 that holds 999 points, by the
rank-one Cholesky append (``gp.Config.update="rank_one"``, O(N²)) and by refactorisation
(``"refactor"``, O(N³)); ``ratio`` = refactor time / append time (> 1: the append is faster).

LWR rows come from :func:`benchmarks.regression_lwr.lwr_rows` when that module exists.
"""

from __future__ import annotations

import contextlib
import math
import time

import jax
import jax.numpy as jnp
import numpy as np

from mpjax.host.bench import Benchmark, register, row, time_interleaved, time_jax, time_python
from mpjax.regression import gp

SIZES = (100, 1000, 4000)
QUICK_SIZES = (100, 300)
DIMS = (1, 6)
QUERIES = 256
ADD_CAPACITY = 1000
QUICK_ADD_CAPACITY = 200
HYPER = dict(signal_var=0.5625, lengthscale=1.0, noise_var=1e-2)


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
        "rank-one GP append vs refactorisation; LWR queries vs a NumPy reference.",
        run=run,
        notes=__doc__.split("\n\n", 1)[1].strip(),
    )
)
