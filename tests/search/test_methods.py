"""Every registered search method: convergence (quadratic, DMP reaching), NaN costs, vmap, scan, bad input.

Episode-based methods learn from fitness; step-based ones from a rollout record of the
linear-Gaussian policies of :mod:`mpjax.search.step_based`, rolled out by the rollout engine:
a one-shot "bandit" (a = w + noise, cost ‖a − target‖²: a quadratic in w) and a 2-DoF DMP whose
position at t = 0.5 s must hit a target. One compiled runner per (method, problem), shared by
the tests through a cache.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mpjax._struct import pytree_dataclass, static_field
from mpjax.primitives import dmp
from mpjax.search import METHODS, base, step_based
from mpjax.types import TaskSpec

NAMES = METHODS.names()
# These tests compile ~25 small programs and run each for well under a second: XLA's backend
# optimisation would take longer than it saves (it halves the compile time of the test file).
FAST_COMPILE = {"xla_backend_optimization_level": 0}
jit = functools.partial(jax.jit, compiler_options=FAST_COMPILE)
STEP_BASED = [name for name in NAMES if METHODS.get(name).evaluation == "rollouts"]
GRADIENT_STEP_BASED = ("reinforce", "enac")  # action noise (Eq. 9.2); the others parameter noise (Eq. 9.3)


# ---------------------------------------------------------------------------------------------
# Problems


@pytree_dataclass
class Bandit:
    """Actions a_t (n,) for T steps, per-step cost ‖a_t − target‖² / T: J(w) = ‖w − target‖² + const."""

    target: jax.Array
    horizon: int = static_field(default=2)

    @property
    def spec(self):
        n = self.target.shape[0]
        return TaskSpec(
            name="bandit", state_dim=1, obs_dim=1, action_dim=n, context_dim=0, dt=1.0, horizon=self.horizon
        )

    @property
    def action_low(self):
        return jnp.full(self.target.shape, -jnp.inf)

    @property
    def action_high(self):
        return jnp.full(self.target.shape, jnp.inf)

    def reset(self, key):
        return jnp.zeros((1,))

    def step(self, key, state, action):
        return state, -jnp.sum((action - self.target) ** 2) / self.horizon, jnp.zeros((), bool)

    def observe(self, state):
        return state

    def terminal_reward(self, end):
        return jnp.zeros(())


@pytree_dataclass
class Reach:
    """A D-DoF double integrator ÿ = a (the DMP's plant); cost W‖y − target‖² at step ``via_step``."""

    target: jax.Array
    weight: jax.Array
    via_step: int = static_field(default=25)
    horizon: int = static_field(default=50)
    dt: float = static_field(default=0.02)

    @property
    def spec(self):
        d = self.target.shape[0]
        return TaskSpec(
            name="reach", state_dim=2 * d, obs_dim=2 * d, action_dim=d, context_dim=0, dt=self.dt, horizon=self.horizon
        )

    @property
    def action_low(self):
        return jnp.full(self.target.shape, -jnp.inf)

    @property
    def action_high(self):
        return jnp.full(self.target.shape, jnp.inf)

    def reset(self, key):
        return dict(x=jnp.zeros((2 * self.target.shape[0],)), t=jnp.zeros((), jnp.int32))

    def step(self, key, state, action):
        d = self.target.shape[0]
        y, yd = state["x"][:d], state["x"][d:]
        y1 = y + self.dt * yd + 0.5 * self.dt**2 * action  # exact for an acceleration held over the step
        t1 = state["t"] + 1
        miss = jnp.where(t1 == self.via_step, self.weight * jnp.sum((y1 - self.target) ** 2), 0.0)
        return dict(x=jnp.concatenate([y1, yd + self.dt * action]), t=t1), -miss, jnp.zeros((), bool)

    def observe(self, state):
        return state["x"]

    def terminal_reward(self, end):
        return jnp.zeros(())


N = 8
TARGET = jnp.linspace(-1.0, 1.0, N)
X0 = jnp.ones((N,))
BANDIT = Bandit(target=TARGET)
D, K = 2, 5
P = D * K
DMP_CONFIG = dmp.Config(n_dims=D, n_basis=K, dt=0.02, n_steps=50, overlap=0.5)  # the tuned pre-0.8 default
DMP_PARAMS = dmp.make_params(DMP_CONFIG, jnp.zeros((D, K)), y0=0.0, goal=1.0, tau=1.0)
REACH = Reach(target=jnp.array([0.3, 1.4]), weight=jnp.asarray(100.0))  # the unforced DMP passes (1, 1)
W0 = jnp.zeros((P,))


def quadratic(x):
    return jnp.sum((x - TARGET) ** 2)


# Per method and problem: config and params overrides (defaults otherwise), exploration noise
# of the step-based policies, generations. DMP weights are O(100–600) at the optimum, hence the
# large exploration scales there; the vanilla gradient of REINFORCE is badly scaled in them
# (its step needs α ≈ 1/curvature ≈ 10⁴), so it runs with Adam on the DMP.
SETTINGS = {
    "quadratic": {
        "_default": dict(generations=60),
        "reinforce": dict(sigma=0.5, generations=80),
        "enac": dict(sigma=0.5),
        "power": dict(config=dict(horizon=2), sigma=0.5),
        "pi2": dict(sigma=0.3),
    },
    "dmp": {
        "_default": dict(generations=50, params=dict(sigma0=150.0)),  # sigma0: CMA-ES, CEM, PGPE, RWR
        "finite_difference": dict(params=dict(delta=10.0, learning_rate=5000.0)),
        "reinforce": dict(config=dict(optimizer="adam"), params=dict(learning_rate=30.0), sigma=20.0),
        "enac": dict(params=dict(learning_rate=1.0), sigma=20.0),
        "power": dict(config=dict(horizon=50), sigma=100.0),
        "pi2": dict(sigma=100.0),
    },
}


def _setting(problem, name):
    out = dict(config={}, params={}, sigma=None)
    out.update(SETTINGS[problem]["_default"])
    out.update(SETTINGS[problem].get(name, {}))
    return out


def _make(name, problem, n):
    method = METHODS.get(name)
    s = _setting(problem, name)
    config = method.config(n=n, **s["config"])
    params = method.default_params(config)
    fields = set(params.__dataclass_fields__)
    params = params.replace(**{k: jnp.asarray(v, jnp.float32) for k, v in s["params"].items() if k in fields})
    return method, config, params, s


def _policy(name, features):
    if name in GRADIENT_STEP_BASED:
        return step_based.LinearGaussianPolicy(features=features, noise="action", hold="step")
    return step_based.LinearGaussianPolicy(features=features, noise="parameter", hold="episode")


def _with_nans(evaluate, rate):
    """Make a fraction ``rate`` of the evaluations NaN (fitness, or a rollout's costs)."""

    def wrapped(key, samples):
        eval_key, nan_key = jax.random.split(key)
        out = evaluate(eval_key, samples)
        bad = jax.random.uniform(nan_key, (samples.shape[0],)) < rate
        if isinstance(out, step_based.StepRollouts):
            return out.replace(
                cost=jnp.where(bad, jnp.nan, out.cost), step_costs=jnp.where(bad[:, None], jnp.nan, out.step_costs)
            )
        return jnp.where(bad, jnp.nan, out)

    return wrapped


def _evaluate(name, problem, s):
    method = METHODS.get(name)
    if problem == "quadratic":
        if method.evaluation == "fitness":
            return lambda key, x: jax.vmap(quadratic)(x)
        return step_based.make_evaluate(BANDIT, _policy(name, step_based.identity_features), TARGET, s["sigma"])
    if method.evaluation == "fitness":
        return step_based.make_fitness(REACH, step_based.dmp_policy(DMP_CONFIG, "none"), DMP_PARAMS)
    policy = step_based.dmp_policy(DMP_CONFIG, *(("action", "step") if name in GRADIENT_STEP_BASED else ()))
    return step_based.make_evaluate(REACH, policy, DMP_PARAMS, s["sigma"])


def _own_count(method):
    """The method with its tell's ``nonfinite`` kept as ``method_nonfinite`` (the driver overwrites ``nonfinite``)."""

    class Counting(type(method)):
        def tell(self, *args):
            state, metrics = super().tell(*args)
            return state, {**metrics, "method_nonfinite": metrics["nonfinite"]}

    return Counting(**{f.name: getattr(method, f.name) for f in dataclasses.fields(method)})


def _run_fn(name, problem):
    """(key, nan_rate) -> SearchResult of ``name`` on ``problem``, not compiled."""
    n = N if problem == "quadratic" else P
    method, config, params, s = _make(name, problem, n)
    method = _own_count(method)
    evaluate = _evaluate(name, problem, s)
    start = X0 if problem == "quadratic" else W0

    def run(key, rate):
        return base.run(key, method, _with_nans(evaluate, rate), start, config, params, s["generations"])

    return run


@functools.cache
def runner(name, problem):
    """The compiled :func:`_run_fn` (one compilation per method and problem, shared by the tests)."""
    return jit(_run_fn(name, problem))


DMP_COST = jit(
    lambda w: step_based.make_fitness(REACH, step_based.dmp_policy(DMP_CONFIG, "none"), DMP_PARAMS)(
        jax.random.PRNGKey(0), w[None]
    )[0]
)


def _reduction(name, problem, result):
    center = METHODS.get(name).center(result.state)
    if problem == "quadratic":
        return float(quadratic(center) / quadratic(X0))
    return float(DMP_COST(center) / DMP_COST(W0))


# ---------------------------------------------------------------------------------------------
# Convergence and NaN handling


@pytest.mark.parametrize("name", NAMES)
def test_quadratic(name):
    result = runner(name, "quadratic")(jax.random.PRNGKey(0), jnp.float32(0.0))
    assert _reduction(name, "quadratic", result) <= 0.1
    assert int(result.metrics["nonfinite"].sum()) == 0
    assert np.all(np.isfinite(np.asarray(METHODS.get(name).center(result.state))))


@pytest.mark.parametrize("name", NAMES)
def test_nan_costs_are_worst_and_counted(name):
    result = runner(name, "quadratic")(jax.random.PRNGKey(1), jnp.float32(0.15))
    counted = np.asarray(result.metrics["method_nonfinite"])  # tell sanitises and counts by itself
    assert counted.sum() > 0
    np.testing.assert_array_equal(counted, np.asarray(result.metrics["nonfinite"]))  # == the driver's count
    assert _reduction(name, "quadratic", result) <= 0.1
    assert np.isfinite(float(result.best_f))
    for leaf in jax.tree.leaves(result.state):
        if jnp.issubdtype(leaf.dtype, jnp.floating):
            assert np.all(np.isfinite(np.asarray(leaf)))


@pytest.mark.parametrize("name", NAMES)
def test_dmp_reaching(name):
    result = runner(name, "dmp")(jax.random.PRNGKey(0), jnp.float32(0.0))
    assert _reduction(name, "dmp", result) <= 0.1


# ---------------------------------------------------------------------------------------------
# Batching and the driver


@pytest.mark.parametrize("name", ["pgpe"])
def test_vmap_over_runs_equals_separate_runs(name):
    run = runner(name, "quadratic")
    keys = jax.random.split(jax.random.PRNGKey(3), 3)
    rates = jnp.zeros((3,), jnp.float32)
    batched = jit(jax.vmap(_run_fn(name, "quadratic")))(keys, rates)
    for i in range(3):
        single = run(keys[i], rates[i])
        np.testing.assert_allclose(
            np.asarray(METHODS.get(name).center(batched.state))[i],
            np.asarray(METHODS.get(name).center(single.state)),
            rtol=1e-4,
            atol=1e-5,
        )
        np.testing.assert_allclose(
            np.asarray(batched.metrics["best_f"])[i], np.asarray(single.metrics["best_f"]), rtol=1e-4, atol=1e-6
        )


def test_run_in_scan_equals_python_loop():
    """base.run (one lax.scan) == ask → evaluate → tell in a Python loop with the same keys (PoWER)."""
    name = "power"
    method, config, params, s = _make(name, "quadratic", N)
    key = jax.random.PRNGKey(5)
    scanned = runner(name, "quadratic")(key, jnp.float32(0.0))

    init_key, loop_key = jax.random.split(key)
    state = method.init(init_key, X0, config, params)
    ask = jit(lambda k, st: method.ask(k, st, config, params))
    tell = jit(lambda st, x, ev: method.tell(st, x, ev, config, params))
    evaluate = jit(_with_nans(_evaluate(name, "quadratic", s), jnp.float32(0.0)))
    for g, k in enumerate(jax.random.split(loop_key, s["generations"])):
        ask_key, eval_key = jax.random.split(k)
        samples, state = ask(ask_key, state)
        state, metrics = tell(state, samples, evaluate(eval_key, samples))
        np.testing.assert_allclose(
            float(metrics["step_norm"]), float(scanned.metrics["step_norm"][g]), rtol=1e-4, atol=1e-6
        )
    np.testing.assert_allclose(np.asarray(state.mean), np.asarray(scanned.state.mean), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(np.asarray(state.buffer.cost), np.asarray(scanned.state.buffer.cost), rtol=1e-5)


# ---------------------------------------------------------------------------------------------
# The step-based record


def test_record_of_dmp_rollouts():
    """The rollout record: Σ step costs = cost, DMP features, held parameter noise, the likelihood gradients."""
    key = jax.random.PRNGKey(7)
    w = jax.random.normal(key, (3, P)) * 50
    sigma = 5.0 * jnp.ones((P,))
    held = step_based.make_evaluate(REACH, step_based.dmp_policy(DMP_CONFIG, "parameter", "episode"), DMP_PARAMS, sigma)
    rec = jit(held)(key, w)
    assert rec.features.shape == (3, REACH.horizon, D, P) and rec.noise.shape == (3, REACH.horizon, P)
    np.testing.assert_allclose(np.asarray(rec.step_costs.sum(axis=1)), np.asarray(rec.cost), rtol=1e-5)
    assert np.all(np.asarray(rec.mask))
    noise = np.asarray(rec.noise)
    np.testing.assert_allclose(noise, np.broadcast_to(noise[:, :1], noise.shape))  # one ε per episode
    np.testing.assert_allclose(np.asarray(rec.grad_log[:, 0]), noise[:, 0] / 25.0, rtol=1e-5)
    assert np.all(np.asarray(rec.grad_log[:, 1:]) == 0)
    # block-diagonal DMP features: F[d, d·K + i] = Φ_d,i at the phase of step t
    phi_t0, _ = dmp.features(DMP_CONFIG, DMP_PARAMS, jnp.zeros(D), jnp.zeros(D), jnp.ones(()))
    np.testing.assert_allclose(np.asarray(rec.features[0, 0, 0, :K]), np.asarray(phi_t0[0]), rtol=1e-6)
    assert np.all(np.asarray(rec.features[:, :, 0, K:]) == 0)


@pytest.mark.parametrize("noise", ["action", "parameter"])
def test_policy_step_likelihood_gradient(noise):
    """One step of the DMP policy: the action, F⁺-noise and ∇ log π of Eqs. 9.2 / 9.3."""
    policy = step_based.dmp_policy(DMP_CONFIG, noise, "step")
    size = D if noise == "action" else P
    sigma = jnp.linspace(1.0, 2.0, size)
    w = jnp.linspace(-50.0, 80.0, P)
    params = step_based.PolicyParams(weights=w, sigma=sigma, key=jax.random.PRNGKey(1), aux=DMP_PARAMS)
    obs, t = jnp.array([0.1, 0.2, 0.5, -0.3]), jnp.int32(7)
    action, extras = jit(policy)(params, obs, t, jax.random.PRNGKey(2))
    f, k = step_based.DMPFeatures(DMP_CONFIG)(DMP_PARAMS, obs, t)
    f, k, sigma = np.asarray(f, np.float64), np.asarray(k, np.float64), np.asarray(sigma, np.float64)
    np.testing.assert_allclose(np.asarray(extras["features"]), f, rtol=1e-6, atol=1e-9)
    eps_a = np.asarray(action, np.float64) - f @ np.asarray(w, np.float64) - k
    np.testing.assert_allclose(f @ np.asarray(extras["noise"], np.float64), eps_a, rtol=1e-3, atol=1e-4)
    cov = np.diag(sigma**2) if noise == "action" else f @ np.diag(sigma**2) @ f.T  # Σ_a, or F Σ_w Fᵀ
    np.testing.assert_allclose(np.asarray(extras["grad_log"]), f.T @ np.linalg.solve(cov, eps_a), rtol=1e-3, atol=1e-5)


def test_pi2_projection_is_per_dof_for_dmp_features():
    """M ε = Fᵀ(FFᵀ)⁻¹F ε reduces to g_d g_dᵀ ε_d / g_dᵀ g_d per DoF for block-diagonal DMP features."""
    from mpjax.search import pi2

    f, _ = step_based.DMPFeatures(DMP_CONFIG)(DMP_PARAMS, jnp.zeros(2 * D), jnp.int32(10))
    eps = jnp.linspace(-1.0, 1.0, P)
    got = np.asarray(pi2.project(f, eps))
    for d in range(D):
        g, e = np.asarray(f[d, d * K : (d + 1) * K], np.float64), np.asarray(eps[d * K : (d + 1) * K], np.float64)
        np.testing.assert_allclose(got[d * K : (d + 1) * K], g * (g @ e) / (g @ g), rtol=1e-4, atol=1e-6)


def test_prepare_sanitises_and_keeps_cost_to_go_consistent():
    e, t = 3, 4
    rec = step_based.StepRollouts(
        features=jnp.ones((e, t, 1, 2)),
        noise=jnp.ones((e, t, 2)).at[1, 2].set(jnp.nan),
        grad_log=jnp.ones((e, t, 2)),
        step_costs=jnp.array([[1.0, 2.0, 3.0, 4.0], [1.0, 1.0, 1.0, 1.0], [jnp.nan, 0.0, 0.0, 0.0]]),
        mask=jnp.array([[True] * 4, [True] * 4, [True, True, False, False]]),
        cost=jnp.array([10.0, 4.0, jnp.nan]) + jnp.array([0.5, 0.0, 0.0]),  # a bounds penalty of 0.5 on episode 0
    )
    prep = step_based.prepare(rec, e, 2, jnp.float32)
    assert int(prep.nonfinite) == 1
    np.testing.assert_allclose(np.asarray(prep.cost), [10.5, 4.0, 11.5])
    np.testing.assert_allclose(np.asarray(prep.cost_to_go[0]), [10.5, 9.5, 7.5, 4.5])
    np.testing.assert_allclose(np.asarray(prep.cost_to_go[2]), [11.5] * 4)  # non-finite: worst at every step
    assert float(prep.mask[1, 2]) == 0 and float(prep.noise[1, 2, 0]) == 0  # the NaN entry is masked
    np.testing.assert_array_equal(np.asarray(prep.mask[2]), [1, 1, 0, 0])


# ---------------------------------------------------------------------------------------------
# Bad input


def _scale_field(params):
    fields = params.__dataclass_fields__
    for name in ("sigma0", "delta", "learning_rate", "lr_mean", "beta", "h"):
        if name in fields:
            return name
    raise AssertionError(f"no positive hyperparameter in {sorted(fields)}")


@pytest.mark.parametrize("name", NAMES)
def test_bad_input(name):
    method = METHODS.get(name)
    config = method.config(n=4)
    params = method.default_params(config)
    key = jax.random.PRNGKey(0)
    state = method.init(key, jnp.zeros(4), config, params)
    samples, state = jax.eval_shape(lambda st: method.ask(key, st, config, params), state)
    lam = config.popsize

    def tell(samples, evaluation, state=state):  # traced only: the checks run at trace time
        return jax.eval_shape(lambda st, x, ev: method.tell(st, x, ev, config, params), state, samples, evaluation)

    with pytest.raises(ValueError, match="mean"):
        method.init(key, jnp.zeros(5), config, params)
    field = _scale_field(params)
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match=field):
            method.init(key, jnp.zeros(4), config, params.replace(**{field: jnp.asarray(bad)}))
    for lr in ("learning_rate", "lr_mean", "lr_sigma"):
        if lr in params.__dataclass_fields__:
            with pytest.raises(ValueError, match=lr):
                method.init(key, jnp.zeros(4), config, params.replace(**{lr: jnp.asarray(-0.1)}))
    with pytest.raises(ValueError, match="popsize"):
        method.config(n=4, popsize=0)
    if method.evaluation == "fitness":
        with pytest.raises(ValueError, match="samples"):
            tell(jnp.zeros((lam + 1, 4)), jnp.zeros((lam + 1,)))
        with pytest.raises(ValueError, match="fitness"):
            tell(samples, jnp.zeros((lam - 1,)))
    else:
        t = getattr(config, "horizon", 3)
        rec = step_based.StepRollouts(
            features=jnp.zeros((lam, t, 1, 4)),
            noise=jnp.zeros((lam, t, 4)),
            grad_log=jnp.zeros((lam, t, 4)),
            step_costs=jnp.zeros((lam, t)),
            mask=jnp.ones((lam, t), bool),
            cost=jnp.zeros((lam,)),
        )
        tell(samples, rec)  # the right shapes pass
        with pytest.raises(ValueError, match="samples"):
            tell(jnp.zeros((lam + 1, 4)), rec)
        with pytest.raises(ValueError, match="cost"):
            tell(samples, rec.replace(cost=jnp.zeros((lam + 1,))))
        with pytest.raises(ValueError, match="noise"):
            tell(samples, rec.replace(noise=jnp.zeros((lam, t, 5))))
        with pytest.raises(ValueError, match="StepRollouts"):
            tell(samples, jnp.zeros((lam,)))
        if hasattr(config, "horizon"):  # a fixed-size buffer over T steps
            longer = jax.tree.map(lambda x: jnp.concatenate([x, x[:, :1]], axis=1) if x.ndim > 1 else x, rec)
            with pytest.raises(ValueError, match="horizon"):
                tell(samples, longer)


def test_bad_policy_and_config_input():
    with pytest.raises(ValueError, match="sigma"):
        step_based.make_evaluate(REACH, step_based.dmp_policy(DMP_CONFIG), DMP_PARAMS, 0.0)
    with pytest.raises(ValueError, match="sigma"):
        step_based.make_evaluate(REACH, step_based.dmp_policy(DMP_CONFIG), DMP_PARAMS, -jnp.ones(P))
    with pytest.raises(ValueError, match="noisy policy"):
        step_based.make_evaluate(REACH, step_based.dmp_policy(DMP_CONFIG, "none"), DMP_PARAMS, 1.0)
    with pytest.raises(ValueError, match="hold"):
        step_based.dmp_policy(DMP_CONFIG, "action", "episode")
    with pytest.raises(ValueError, match="noise"):
        step_based.dmp_policy(DMP_CONFIG, "colored")
    with pytest.raises(ValueError, match="dt"):
        step_based.make_evaluate(REACH, step_based.dmp_policy(DMP_CONFIG.replace(dt=0.01)), DMP_PARAMS, 1.0)
    with pytest.raises(ValueError, match="action_dim"):
        step_based.make_fitness(
            Reach(target=jnp.zeros(3), weight=jnp.ones(())), step_based.dmp_policy(DMP_CONFIG), DMP_PARAMS
        )
    with pytest.raises(ValueError, match="even"):
        METHODS.get("pgpe").config(n=3, popsize=7)
    with pytest.raises(ValueError, match="optimizer"):
        METHODS.get("finite_difference").config(n=3, optimizer="lbfgs")
    with pytest.raises(ValueError, match="baseline"):
        METHODS.get("reinforce").config(n=3, baseline="median")
    with pytest.raises(ValueError, match="horizon"):
        METHODS.get("power").config(n=3, horizon=0)
    with pytest.raises(ValueError, match="covariance"):
        METHODS.get("rwr").config(n=3, covariance="banded")
    with pytest.raises(ValueError, match="elite_fraction"):
        METHODS.get("cem").config(n=3, elite_fraction=1.5)
