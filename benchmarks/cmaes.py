"""Benchmark ``cmaes``: CMA-ES generations per second against cmaes, pycma and evosax.

Work unit: one generation = ask (λ samples) + the objective (sphere, f(x) = Σ x², vectorised
over the population) + tell, at the default λ = 4 + ⌊3 ln n⌋, from x₀ = 1, σ₀ = 1, in float32
for the JAX codes (NumPy float64 for the host peers). The generation counts are kept small
enough that σ stays far from the floating-point floor (sphere, n = 10: 200 generations reach
f ≈ 1e-20), so every code works in its normal regime.

B3a — single run, n ∈ {10, 70, 300}: mpjax runs G generations of ``cmaes.ask`` → objective →
``cmaes.tell`` in one jitted ``lax.scan`` (the same loop as the evosax peer); the time per
generation is the median call time / G (``us_per_generation``; ``steps_per_s`` =
generations/s). ``minimize_us_per_generation`` is the same search through the driver
:func:`mpjax.search.base.minimize` (bounds off; its fitness sanitising, best-so-far record and
per-generation metrics included). mpjax's default lazy
eigendecomposition is on at n = 300 (every 3rd generation, as pycma's default); the row's
``eager_us_per_generation`` is mpjax with ``lazy_eigen=False`` (an eigendecomposition every
generation, as cmaes and evosax do). Peers, in the same process:

* ``cmaes`` (CyberAgent, ``cmaes.CMA``): its ask/tell loop, one ``ask()`` per sample;
* pycma (``cma.CMAEvolutionStrategy``, ``verbose=-9``): ``ask()`` / ``tell(X, F)``;
* evosax ``CMA_ES``: its jitted ``ask`` / ``tell`` inside one jitted ``lax.scan`` over G
  generations (same λ, σ₀ = ``std_init`` = 1).

The JAX codes (mpjax's variants and evosax) are timed interleaved
(:func:`mpjax.host.bench.time_interleaved`), the host peers one after another. Each peer run
starts from a fresh optimizer (construction is included; it is negligible next
to G generations).

B3a runs on the CPU only (its peers are CPU libraries).

B3b — R ∈ {64, 1024} independent runs at n = 70, ``jax.vmap`` over the runs' keys of the same
ask/tell scan (G generations), rate = R·G generation-runs per second (``steps_per_s``). Peers:
evosax's scan vmapped over the runs' keys on the same device, and pycma one run at a time,
whose cost per generation is measured over a few generations of one run and extrapolated to
R·G (``peer_s``). At n = 70 every code decomposes C every generation (the default gap
⌈1/(10 n (c₁ + c_μ))⌉ is 1), so on the CPU B3b is bound by LAPACK's ``syevd`` — the same
OpenBLAS/LAPACK in all codes — and by its thread pool, recorded per row as ``blas_threads``
(on a loaded 2-core VM OpenBLAS' threads made a 70×70 ``eigh`` up to 25× slower; run with
``OPENBLAS_NUM_THREADS=1`` there).
"""

from __future__ import annotations

import importlib.metadata
import time

import jax
import jax.numpy as jnp
import numpy as np

from mpjax.host.bench import Benchmark, register, row, time_interleaved, time_python
from mpjax.search import base, cmaes

SINGLE_DIMS = (10, 70, 300)
SINGLE_GENERATIONS = {10: 200, 70: 200, 300: 60}
QUICK_SINGLE_DIMS = (10,)
QUICK_GENERATIONS = 20
BATCH_DIM = 70
BATCH_RUNS = (64, 1024)
QUICK_BATCH_RUNS = (64,)
BATCH_GENERATIONS = 50
QUICK_BATCH_GENERATIONS = 10
PYCMA_BATCH_GENERATIONS = 30  # generations of one pycma run timed for the B3b extrapolation


def _sphere(x):
    return jnp.sum(x * x)


def _ours(n: int, generations: int, lazy_eigen: bool | None = None, driver: bool = False):
    """mpjax CMA-ES over G generations in one jitted scan: ask/objective/tell, or ``base.minimize``."""
    config = cmaes.Config(n=n, lazy_eigen=lazy_eigen)
    params = cmaes.default_params(config, sigma0=1.0)
    x0 = jnp.ones((n,), jnp.float32)

    def run(key):
        init_key, loop_key = jax.random.split(key)
        state = cmaes.init(init_key, x0, config, params)

        def generation(state, key):
            samples, state = cmaes.ask(key, state, config, params)
            state, _ = cmaes.tell(state, samples, jnp.sum(samples * samples, axis=1), config, params)
            return state, None

        state, _ = jax.lax.scan(generation, state, jax.random.split(loop_key, generations))
        return state.mean

    def run_minimize(key):
        return base.minimize(key, cmaes.METHOD, _sphere, x0, config, params, generations)

    return (run_minimize if driver else run), config


def _evosax(n: int, popsize: int, generations: int):
    """evosax CMA_ES: its ask/tell in one lax.scan, or None when evosax is missing."""
    try:
        from evosax.algorithms import CMA_ES
    except ImportError:
        return None, None
    version = importlib.metadata.version("evosax")
    es = CMA_ES(population_size=popsize, solution=jnp.zeros((n,), jnp.float32))
    params = es.default_params.replace(std_init=jnp.asarray(1.0, jnp.float32))
    x0 = jnp.ones((n,), jnp.float32)

    def run(key):
        init_key, loop_key = jax.random.split(key)
        state = es.init(init_key, x0, params)

        def generation(state, key):
            ask_key, tell_key = jax.random.split(key)
            population, state = es.ask(ask_key, state, params)
            fitness = jnp.sum(population * population, axis=1)
            state, _ = es.tell(tell_key, population, fitness, state, params)
            return state, None

        state, _ = jax.lax.scan(generation, state, jax.random.split(loop_key, generations))
        return state.mean

    return run, f"evosax {version} CMA_ES (jitted ask/tell in lax.scan)"


def _cmaes_peer(n: int, popsize: int, generations: int):
    try:
        import cmaes as cyber
    except ImportError:
        return None, None

    def run():
        opt = cyber.CMA(mean=np.ones(n), sigma=1.0, population_size=popsize, seed=0)
        for _ in range(generations):
            solutions = []
            for _ in range(opt.population_size):
                x = opt.ask()
                solutions.append((x, float(x @ x)))
            opt.tell(solutions)

    timing = time_python(run)
    return timing.median_s / generations, f"cmaes {cyber.__version__} CMA (ask/tell loop)"


def _pycma_peer(n: int, popsize: int, generations: int):
    try:
        import cma
    except ImportError:
        return None, None

    def run():
        es = cma.CMAEvolutionStrategy(np.ones(n), 1.0, {"verbose": -9, "popsize": popsize, "seed": 1})
        for _ in range(generations):
            X = es.ask()
            es.tell(X, list(np.sum(np.asarray(X) ** 2, axis=1)))

    timing = time_python(run)
    return timing.median_s / generations, f"pycma {cma.__version__} CMAEvolutionStrategy (ask/tell loop)"


def _single_rows(quick: bool) -> list[dict]:
    rows = []
    key = jax.random.key(0)
    for n in QUICK_SINGLE_DIMS if quick else SINGLE_DIMS:
        generations = QUICK_GENERATIONS if quick else SINGLE_GENERATIONS[n]
        run, config = _ours(n, generations)
        # the JAX codes are timed interleaved (A B C A B C ...): like-for-like on a drifting machine
        cases = {"ours": run, "minimize": _ours(n, generations, driver=True)[0]}
        if config.lazy_eigen:
            cases["eager"] = _ours(n, generations, lazy_eigen=False)[0]
        evo, evo_name = _evosax(n, config.popsize, generations)
        if evo is not None:
            cases["evosax"] = evo
        timings = dict(zip(cases, time_interleaved([(f, (key,)) for f in cases.values()]), strict=True))
        timing = timings["ours"]
        per_gen = timing.median_s / generations
        common = dict(
            n=n,
            popsize=config.popsize,
            generations=generations,
            lazy_eigen=config.lazy_eigen,
            us_per_generation=per_gen * 1e6,
            steps_per_s=1.0 / per_gen,
            minimize_us_per_generation=timings["minimize"].median_s / generations * 1e6,
        )
        if "eager" in timings:
            common["eager_us_per_generation"] = timings["eager"].median_s / generations * 1e6
        peers = []
        for peer in (_cmaes_peer, _pycma_peer):
            peer_gen_s, name = peer(n, config.popsize, generations)
            if peer_gen_s is not None:
                peers.append((name, peer_gen_s))
        if "evosax" in timings:
            peers.append((evo_name, timings["evosax"].median_s / generations))
        case = f"B3a single run n={n} λ={config.popsize}"
        for name, peer_gen_s in peers or [(None, None)]:
            extra = dict(common)
            if peer_gen_s is not None:
                extra.update(peer_us_per_generation=peer_gen_s * 1e6, peer_steps_per_s=1.0 / peer_gen_s)
            rows.append(row(case, timing, name, peer_gen_s * generations if peer_gen_s else None, **extra))
    return rows


def _batch_rows(quick: bool, sizes) -> list[dict]:
    rows = []
    n = BATCH_DIM
    generations = QUICK_BATCH_GENERATIONS if quick else BATCH_GENERATIONS
    run, config = _ours(n, generations)
    pycma_gen_s, pycma_name = _pycma_peer(
        n, config.popsize, QUICK_BATCH_GENERATIONS if quick else PYCMA_BATCH_GENERATIONS
    )
    evo, evo_name = _evosax(n, config.popsize, generations)
    for runs in sizes or (QUICK_BATCH_RUNS if quick else BATCH_RUNS):
        keys = jax.random.split(jax.random.key(1), runs)
        cases = [(jax.vmap(run), (keys,))] + ([(jax.vmap(evo), (keys,))] if evo is not None else [])
        timings = time_interleaved(cases)
        timing = timings[0]
        work = runs * generations
        common = dict(
            n=n, popsize=config.popsize, runs=runs, generations=generations, steps_per_s=work / timing.median_s
        )
        peers = []
        if evo is not None:
            peers.append((evo_name + ", vmapped", timings[1].median_s))
        if pycma_gen_s is not None:
            peers.append((pycma_name + ", one run at a time, extrapolated", pycma_gen_s * work))
        case = f"B3b {runs} runs n={n} λ={config.popsize}"
        for name, peer_s in peers or [(None, None)]:
            rows.append(row(case, timing, name, peer_s, peer_steps_per_s=work / peer_s if peer_s else None, **common))
    return rows


def _blas_threads() -> str | None:
    """The BLAS/LAPACK thread pools loaded in this process (LAPACK's eigh dominates at n ≥ 70)."""
    try:
        import threadpoolctl
    except ImportError:
        return None
    pools = threadpoolctl.threadpool_info()
    return ", ".join(f"{p['internal_api']}:{p['num_threads']}" for p in pools) or None


def run(quick: bool, sizes: tuple[int, ...] | None = None) -> list[dict]:
    t0 = time.perf_counter()
    # B3a's targets are single runs against CPU libraries: a GPU run measures B3b only
    single = _single_rows(quick) if quick or jax.devices()[0].platform == "cpu" else []
    rows = single + _batch_rows(quick, sizes)
    threads = _blas_threads()
    for r in rows:
        r.setdefault("benchmark_wall_s", time.perf_counter() - t0)
        r.setdefault("blas_threads", threads)
    return rows


register(
    Benchmark(
        name="cmaes",
        description="CMA-ES generations/s: single runs (B3a) vs cmaes, pycma and evosax; "
        "vmapped independent runs (B3b) vs evosax and a pycma loop.",
        run=run,
        notes=__doc__.split("\n\n", 1)[1].strip(),
    )
)
