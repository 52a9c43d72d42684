"""CMA-ES: pycma's constants, one generation against a NumPy reference, convergence vs pycma, protocol."""

from __future__ import annotations

import concurrent.futures
import math

import cma
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mpjax.search import base, cmaes


def _pycma(n: int, active: bool = True, popsize: int | None = None) -> cma.CMAEvolutionStrategy:
    opts = {"verbose": -9, "seed": 1, "CMA_active": active}
    if popsize is not None:
        opts["popsize"] = popsize
    return cma.CMAEvolutionStrategy(n * [0.0], 1.0, opts)


# ---------------------------------------------------------------------------------------
# Default constants


@pytest.mark.parametrize("n", [2, 10, 70])
def test_default_constants_equal_pycma(n):
    config = cmaes.Config(n=n)
    es = _pycma(n)
    sp = es.sp
    c = cmaes.default_constants(config)
    assert config.popsize == sp.popsize == 4 + math.floor(3 * math.log(n))
    assert config.mu == sp.weights.mu
    np.testing.assert_allclose(c["weights"], np.asarray(sp.weights), rtol=1e-13, atol=1e-16)
    for ours, theirs in [
        ("mueff", sp.weights.mueff),
        ("c_c", sp.cc),
        ("c_1", sp.c1),
        ("c_mu", sp.cmu),
        ("c_sigma", es.adapt_sigma.cs),
        ("d_sigma", es.adapt_sigma.damps),
        ("c_m", sp.cmean),
        ("chi_n", cma.utilities.math.Mh.chiN(n)),
    ]:
        np.testing.assert_allclose(c[ours], theirs, rtol=1e-12, err_msg=ours)
    # what the sampler really uses in pycma's tell (c1, cmu) and its lazy gap
    sm = es.sm.parameters(mueff=sp.weights.mueff, lam=sp.popsize)
    np.testing.assert_allclose([c["c_1"], c["c_mu"]], [sm["c1"], sm["cmu"]], rtol=1e-12)
    assert c["eigen_gap"] == max(1, math.ceil(es.sm.lazy_update_gap))
    # active CMA: C never grows by the decay term (c₁ + c_μ Σw ≥ 0); no decay at all unless the
    # positive-definiteness or μ⁻_eff limit binds (it does at n = 2)
    decay = c["c_1"] + c["c_mu"] * c["weights"].sum()
    assert decay >= -1e-14
    if n >= 10:
        np.testing.assert_allclose(decay, 0.0, atol=1e-14)
    # the tutorial's positive-only variant
    passive = cmaes.default_constants(cmaes.Config(n=n, active=False))
    np.testing.assert_allclose(passive["weights"], np.asarray(_pycma(n, active=False).sp.weights), rtol=1e-13)
    assert np.all(passive["weights"][config.mu :] == 0)


def test_default_params_dtype_and_overrides():
    config = cmaes.Config(n=5, popsize=9)
    params = cmaes.default_params(config, sigma0=0.3)
    assert params.weights.shape == (9,) and params.weights.dtype == jnp.float32
    assert float(params.sigma0) == pytest.approx(0.3)
    es = _pycma(5, popsize=9)
    np.testing.assert_allclose(np.asarray(params.weights), np.asarray(es.sp.weights), rtol=1e-6)
    assert cmaes.Config(n=300).lazy_eigen and not cmaes.Config(n=10).lazy_eigen
    assert int(cmaes.default_params(cmaes.Config(n=300)).eigen_gap) == 3


# ---------------------------------------------------------------------------------------
# One generation against a NumPy float64 reference written from the tutorial's equations


def _reference_generation(m, sigma, C, ps, pc, g, X, f, sp, cs, ds, chi):
    """Hansen (2016), Eqs. 41–47 and h_σ, with constants from pycma's ``sp`` (independent of mpjax)."""
    n = m.size
    w = np.asarray(sp.weights, np.float64)
    mu = int(sp.weights.mu)
    mueff, cc, c1, cmu = sp.weights.mueff, sp.cc, sp.c1, sp.cmu
    evals, vecs = np.linalg.eigh(C)
    c_inv_sqrt = vecs @ np.diag(evals**-0.5) @ vecs.T
    order = np.argsort(f, kind="stable")
    ys = [(X[k] - m) / sigma for k in order]
    y_w = sum(w[i] * ys[i] for i in range(mu))  # Eq. 41
    m_new = m + 1.0 * sigma * y_w  # Eq. 42
    ps_new = (1 - cs) * ps + math.sqrt(cs * (2 - cs) * mueff) * (c_inv_sqrt @ y_w)  # Eq. 43
    norm_ps = np.linalg.norm(ps_new)
    hsig = norm_ps / math.sqrt(1 - (1 - cs) ** (2 * (g + 1))) < (1.4 + 2 / (n + 1)) * chi
    pc_new = (1 - cc) * pc + hsig * math.sqrt(cc * (2 - cc) * mueff) * y_w  # Eq. 45
    w_circ = [w[i] if w[i] >= 0 else w[i] * n / np.sum((c_inv_sqrt @ ys[i]) ** 2) for i in range(len(w))]  # Eq. 46
    delta = (1 - hsig) * cc * (2 - cc)
    C_new = (1 + c1 * delta - c1 - cmu * w.sum()) * C + c1 * np.outer(pc_new, pc_new)  # Eq. 47
    for i in range(len(w)):
        C_new = C_new + cmu * w_circ[i] * np.outer(ys[i], ys[i])
    sigma_new = sigma * math.exp(cs / ds * (norm_ps / chi - 1))  # Eq. 44
    return m_new, sigma_new, C_new, ps_new, pc_new, hsig


_tell = jax.jit(cmaes.tell, static_argnums=3)


@pytest.mark.parametrize(("active", "stall"), [(True, False), (True, True), (False, False)])
def test_one_generation_equals_numpy_reference(x64, active, stall):
    n = 6
    # Config.active only selects the default weights, which live in Params: one program for all cases
    config = cmaes.Config(n=n, lazy_eigen=False)
    params = cmaes.default_params(cmaes.Config(n=n, active=active), sigma0=0.7)
    lam = config.popsize
    rng = np.random.default_rng(3)
    A = rng.normal(size=(n, n))
    C = A @ A.T / n + 0.3 * np.eye(n)
    m = rng.normal(size=n)
    sigma = 0.7
    ps = rng.normal(size=n) * (6.0 if stall else 0.3)
    pc = rng.normal(size=n) * 0.3
    g = 4
    X = m + sigma * rng.normal(size=(lam, n)) @ np.linalg.cholesky(C).T
    f = rng.normal(size=lam)
    evals, vecs = np.linalg.eigh(C)
    state = cmaes.init(jax.random.key(0), jnp.asarray(m), config, params).replace(
        sigma=jnp.asarray(sigma),
        C=jnp.asarray(C),
        B=jnp.asarray(vecs),
        D=jnp.asarray(np.sqrt(evals)),
        p_sigma=jnp.asarray(ps),
        p_c=jnp.asarray(pc),
        generation=jnp.asarray(g, jnp.int32),
    )
    new, metrics = _tell(state, jnp.asarray(X), jnp.asarray(f), config, params)

    es = _pycma(n, active=active)
    ref = _reference_generation(
        m, sigma, C, ps, pc, g, X, f, es.sp, es.adapt_sigma.cs, es.adapt_sigma.damps, cma.utilities.math.Mh.chiN(n)
    )
    m_ref, sigma_ref, C_ref, ps_ref, pc_ref, hsig_ref = ref
    assert bool(metrics["hsig"]) == hsig_ref == (not stall)
    np.testing.assert_allclose(new.mean, m_ref, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(new.sigma, sigma_ref, rtol=1e-12)
    np.testing.assert_allclose(new.p_sigma, ps_ref, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(new.p_c, pc_ref, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(new.C, C_ref, rtol=1e-12, atol=1e-14)
    B, D = np.asarray(new.B), np.asarray(new.D)
    np.testing.assert_allclose((B * D**2) @ B.T, C_ref, rtol=1e-10, atol=1e-12)
    assert int(new.generation) == g + 1 and int(metrics["rejected"]) == 0 and int(metrics["eigen_updated"]) == 1


# ---------------------------------------------------------------------------------------
# Convergence against pycma

N_CONV = 10
SEEDS = 20
GENERATIONS = 1000
TARGET = 1e-8
_ELLI_SCALE = 10.0 ** (6 * np.arange(N_CONV) / (N_CONV - 1))
PROBLEMS = {  # name: (x0, numpy objective)
    "sphere": (np.ones(N_CONV), lambda x: float(np.sum(x**2))),
    "ellipsoid": (np.ones(N_CONV), lambda x: float(np.sum(_ELLI_SCALE * x**2))),
    "rosenbrock": (np.zeros(N_CONV), lambda x: float(np.sum(100 * (x[1:] - x[:-1] ** 2) ** 2 + (1 - x[:-1]) ** 2))),
}


FAILING = len(PROBLEMS)  # index of a 4th problem: the sphere where evaluations fail
_HASH = 1e6 * np.sqrt(np.arange(2.0, 2.0 + N_CONV))


def _objective(x, problem):
    """All problems in one traced function, so one program serves all runs.

    Problem ``FAILING`` is the sphere where about 20 % of the evaluations return NaN and 5 %
    +inf, decided by a hash of x that is fine-grained down to the final step sizes.
    """
    sphere = jnp.sum(x**2)
    ellipsoid = jnp.sum(jnp.asarray(_ELLI_SCALE, x.dtype) * x**2)
    rosenbrock = jnp.sum(100 * (x[1:] - x[:-1] ** 2) ** 2 + (1 - x[:-1]) ** 2)
    u = jnp.mod(jnp.sin(jnp.sum(x * jnp.asarray(_HASH, x.dtype))) * 43758.5453, 1.0)
    failing = jnp.where(u < 0.2, jnp.nan, jnp.where(u > 0.95, jnp.inf, sphere))
    return jnp.stack([sphere, ellipsoid, rosenbrock, failing])[problem]


def _evaluations_to_target(best_f: np.ndarray, popsize: int) -> np.ndarray:
    hit = best_f < TARGET
    return np.where(hit.any(axis=-1), (hit.argmax(axis=-1) + 1) * popsize, np.inf)


def _pycma_evaluations(x0, f, seed, popsize):
    es = cma.CMAEvolutionStrategy(list(x0), 1.0, {"verbose": -9, "seed": seed + 1, "popsize": popsize})
    for _ in range(GENERATIONS):
        X = es.ask()
        F = [f(np.asarray(x)) for x in X]
        es.tell(X, F)
        if min(F) < TARGET:
            return es.countevals
    return np.inf


def test_convergence_matches_pycma(x64):
    config = cmaes.Config(n=N_CONV)
    params = cmaes.default_params(config, sigma0=1.0)
    names = list(PROBLEMS)
    problems = jnp.repeat(jnp.arange(len(names) + 1), SEEDS)
    starts = [PROBLEMS[k][0] for k in names] + [np.ones(N_CONV)]
    x0 = jnp.asarray(np.repeat(np.stack(starts), SEEDS, axis=0))
    keys = jax.random.split(jax.random.key(2024), (len(names) + 1) * SEEDS)

    def one_run(key, problem, mean):
        return base.minimize(key, cmaes.METHOD, lambda x: _objective(x, problem), mean, config, params, GENERATIONS)

    def pycma_runs():
        return {
            name: [_pycma_evaluations(x0_np, f, s, config.popsize) for s in range(SEEDS)]
            for name, (x0_np, f) in PROBLEMS.items()
        }

    # pycma (Python, holds the GIL) runs in a thread while XLA compiles and runs ours (releases it)
    with concurrent.futures.ThreadPoolExecutor(max_workers=1) as pool:
        peer_future = pool.submit(pycma_runs)
        result = jax.block_until_ready(jax.jit(jax.vmap(one_run))(keys, problems, x0))
        peers = peer_future.result()
    assert int(jnp.sum(result.metrics["rejected"])) == 0
    ours = _evaluations_to_target(np.asarray(result.metrics["best_f"]), config.popsize)
    ours = ours.reshape(len(names) + 1, SEEDS)
    report = {}
    for i, name in enumerate(names):
        peer = peers[name]
        ours_med, peer_med = float(np.median(ours[i])), float(np.median(peer))
        report[name] = (ours_med, peer_med, int(np.isinf(ours[i]).sum()), int(np.isinf(peer).sum()))
    print("\nevaluations to f < 1e-8, median over", SEEDS, "seeds (ours, pycma, ours failed, pycma failed):", report)
    for name, (ours_med, peer_med, _, _) in report.items():
        assert np.isfinite(ours_med), name
        assert ours_med <= 1.5 * peer_med, (name, ours_med, peer_med)
        assert ours_med >= peer_med / 1.5, (name, ours_med, peer_med)  # a large gain would be a bug too
    assert report["sphere"][2] == report["ellipsoid"][2] == 0

    # NaN/inf fitness: every run still converges, the failures are counted
    failing = ours[FAILING]
    nonfinite = np.asarray(result.metrics["nonfinite"]).reshape(len(names) + 1, SEEDS, GENERATIONS)[FAILING]
    print("sphere with 20 % NaN and 5 % inf evaluations: median evaluations", np.median(failing))
    assert np.all(np.isfinite(failing))
    assert np.median(failing) < 2.5 * report["sphere"][0]
    assert 0.15 * config.popsize < nonfinite.mean() < 0.35 * config.popsize
    assert np.all(np.isfinite(np.asarray(result.state.C))) and np.all(np.asarray(result.state.sigma) > 0)


# ---------------------------------------------------------------------------------------
# Protocol: scan == Python loop, vmap == separate runs, no recompiles

N_SMALL = 4
G_SMALL = 30


def _sphere(x):
    return jnp.sum((x - 0.5) ** 2)


def _python_loop(key, mean, config, params, n_generations):
    """base.run's key schedule in a Python loop; one jitted ask → objective → tell per generation."""

    @jax.jit
    def generation(key, state):
        samples, state = cmaes.ask(key, state, config, params)
        return cmaes.tell(state, samples, jax.vmap(_sphere)(samples), config, params)

    init_key, loop_key = jax.random.split(key)
    state = cmaes.init(init_key, mean, config, params)
    sigmas = []
    for k in jax.random.split(loop_key, n_generations):
        ask_key, _ = jax.random.split(k)
        state, metrics = generation(ask_key, state)
        sigmas.append(metrics["sigma"])
    return state, jnp.stack(sigmas)


def test_minimize_scan_equals_python_loop_and_vmap_equals_separate_runs():
    config = cmaes.Config(n=N_SMALL)
    params = cmaes.default_params(config, sigma0=0.3)
    mean = jnp.zeros(N_SMALL)
    run = jax.jit(lambda key: base.minimize(key, "cmaes", _sphere, mean, config, params, G_SMALL))
    keys = jax.random.split(jax.random.key(7), 3)
    scanned = run(keys[0])
    state, sigmas = _python_loop(keys[0], mean, config, params, G_SMALL)
    np.testing.assert_allclose(scanned.metrics["sigma"], sigmas, rtol=1e-4)
    np.testing.assert_allclose(scanned.state.mean, state.mean, rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(scanned.state.C, state.C, rtol=1e-4, atol=1e-7)
    assert float(scanned.best_f) < float(jax.vmap(_sphere)(mean[None])[0])

    batched = jax.jit(jax.vmap(lambda key: base.minimize(key, "cmaes", _sphere, mean, config, params, G_SMALL)))(keys)
    for i, key in enumerate(keys):
        single = run(key)
        np.testing.assert_allclose(batched.state.mean[i], single.state.mean, rtol=1e-4, atol=1e-6)
        np.testing.assert_allclose(batched.metrics["sigma"][i], single.metrics["sigma"], rtol=1e-4)
        np.testing.assert_allclose(batched.best_f[i], single.best_f, rtol=1e-3, atol=1e-8)
    assert run._cache_size() == 1  # three keys, one compilation (no recompiles)


def test_lazy_eigendecomposition_every_gap_generations():
    config = cmaes.Config(n=N_SMALL, lazy_eigen=True)
    params = cmaes.default_params(config, sigma0=0.3).replace(eigen_gap=jnp.asarray(3, jnp.int32))
    mean = jnp.zeros(N_SMALL)

    def run(key):
        return base.minimize(key, "cmaes", _sphere, mean, config, params, G_SMALL)

    result = jax.jit(jax.vmap(run))(jax.random.split(jax.random.key(1), 2))
    updated = np.asarray(result.metrics["eigen_updated"])
    expected = (np.arange(1, G_SMALL + 1) % 3 == 0).astype(np.int32)
    np.testing.assert_array_equal(updated, np.broadcast_to(expected, updated.shape))
    assert np.all(np.asarray(result.best_f) < 1e-3)
    # the counter stays unbatched under vmap of minimize, so lax.cond stays a real branch
    jaxpr = jax.make_jaxpr(jax.vmap(run))(jax.random.split(jax.random.key(1), 2))
    assert "cond[" in str(jaxpr)


# ---------------------------------------------------------------------------------------
# Non-finite fitness and samples in tell itself (the driver's part is in the convergence test)


def test_tell_is_robust_to_nonfinite_fitness_and_samples(x64):
    config = cmaes.Config(n=6, lazy_eigen=False)  # the reference test's program
    params = cmaes.default_params(config, sigma0=0.3)
    lam = config.popsize
    state = cmaes.init(jax.random.key(0), jnp.zeros(6), config, params)
    samples, _ = cmaes.ask(jax.random.key(1), state, config, params)
    some_bad = jnp.full((lam,), jnp.nan).at[0].set(-jnp.inf).at[1].set(1.0).at[2].set(jnp.inf)
    for fitness in (some_bad, jnp.full((lam,), jnp.nan)):
        new, metrics = _tell(state, samples, fitness, config, params)
        assert int(metrics["nonfinite"]) == int(jnp.sum(~jnp.isfinite(fitness)))
        assert int(metrics["rejected"]) == 0
        assert all(bool(jnp.all(jnp.isfinite(leaf))) for leaf in jax.tree.leaves(new))
    # the one finite cost ranks first; -inf, +inf and NaN rank worst, ties kept in sample order
    new, _ = _tell(state, samples, some_bad, config, params)
    y = np.asarray((samples - state.mean[None, :]) / state.sigma)
    w = np.asarray(params.weights)
    order = [1, 0, *range(2, config.mu)]
    expected_step = sum(w[i] * y[k] for i, k in enumerate(order))
    np.testing.assert_allclose((new.mean - state.mean) / state.sigma, expected_step, rtol=1e-12, atol=1e-14)
    # a non-finite sample cannot poison the state: it is told as the mean with the worst cost
    # (base.Method.tell), and the update learns from the other samples
    costs = jnp.arange(lam) * 1.0
    new, metrics = _tell(state, samples.at[0, 0].set(jnp.nan), costs, config, params)
    assert int(metrics["nonfinite_samples"]) == 1 and int(metrics["rejected"]) == 0
    same, _ = _tell(state, samples.at[0].set(state.mean), costs.at[0].set(jnp.nan), config, params)
    for a, b in zip(jax.tree.leaves(new), jax.tree.leaves(same), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert int(new.generation) == 1 and not np.array_equal(new.mean, state.mean)


# ---------------------------------------------------------------------------------------
# Bad input


def test_bad_input_raises():
    config = cmaes.Config(n=3)
    params = cmaes.default_params(config)
    state = cmaes.init(jax.random.key(0), jnp.zeros(3), config, params)
    samples, _ = cmaes.ask(jax.random.key(1), state, config, params)
    fitness = jnp.zeros(config.popsize)
    with pytest.raises(ValueError, match="samples has shape"):
        cmaes.tell(state, samples[:-1], fitness[:-1], config, params)
    with pytest.raises(ValueError, match="samples has shape"):
        cmaes.tell(state, samples.T, fitness, config, params)
    with pytest.raises(ValueError, match="fitness has shape"):
        cmaes.tell(state, samples, fitness[:, None], config, params)
    for sigma0 in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="sigma0"):
            cmaes.default_params(config, sigma0=sigma0)
        with pytest.raises(ValueError, match="sigma0"):
            cmaes.init(jax.random.key(0), jnp.zeros(3), config, params.replace(sigma0=jnp.asarray(sigma0)))
    with pytest.raises(ValueError, match="mean has shape"):
        cmaes.init(jax.random.key(0), jnp.zeros(4), config, params)
    with pytest.raises(ValueError, match="low < high"):
        base.make_bounds(jnp.zeros(3), jnp.array([1.0, 0.0, 1.0]))
    with pytest.raises(ValueError, match="low < high"):
        base.make_bounds(1.0, 0.5, n=3)
    with pytest.raises(ValueError, match=r"Config\.n"):
        cmaes.Config(n=0)
    with pytest.raises(ValueError, match=r"Config\.popsize"):
        cmaes.Config(n=3, popsize=1)
    with pytest.raises(ValueError, match=r"Config\.active"):
        cmaes.Config(n=3, active="yes")
