"""Hostile calls of the library's public constructors and entry points, and the check each must pass.

Shared by ``tests/reliability/test_fuzz_api.py`` and ``scripts/fuzz.py``. The contract (DESIGN.md
rule 8, issue 26): a call with bad input — a wrong shape or dtype, an empty array, NaN/inf
entries, a non-PSD metric or cost, a zero or negative duration, bandwidth or variance — raises a
``ValueError`` whose message names the argument, at the Python boundary; or it returns a finite
result. Any other exception, or a non-finite result, is a failure (:func:`check`).

A case is a thunk plus the names its error may give; the strategies keep the shapes tiny and few
(n = 3 search dimensions, 4-step plans, GPs of capacity 4), so that the compiled programs are
reused across cases: most cases differ in values, not in shapes, and the bad ones are refused
before anything compiles.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from hypothesis import strategies as st

N = 3  # search dimension of the search cases
POPSIZE = 6


@dataclasses.dataclass(frozen=True)
class ApiCase:
    """``call()`` must raise a ValueError naming one of ``names``, or return ``finite(result)``
    with finite float arrays only."""

    label: str
    call: Callable[[], Any] = dataclasses.field(repr=False)
    names: tuple[str, ...]
    finite: Callable[[Any], Any] = dataclasses.field(default=lambda r: r, repr=False)


class NonFinite(AssertionError):
    """A call returned NaN/inf where its result must be finite."""


def check(case: ApiCase) -> None:
    try:
        result = case.call()
    except ValueError as err:
        text = str(err)
        assert any(n in text for n in case.names), f"{case.label}: ValueError names none of {case.names}: {text!r}"
        return
    leaves = jax.tree.leaves(case.finite(result))
    for leaf in leaves:
        a = np.asarray(leaf)
        if a.dtype.kind in "fc" and not np.all(np.isfinite(a)):
            raise NonFinite(f"{case.label}: returned non-finite values (no ValueError): {a.ravel()[:8]!r}")


# ---------------------------------------------------------------------------------------
# values


FLOAT_BAD = st.sampled_from([math.nan, math.inf, -math.inf, 0.0, -1.0, -1e-30, 1e39])
SCALAR_BAD = st.one_of(FLOAT_BAD, st.sampled_from(["x", None, True, (), (1.0, 2.0), [[1.0]]]))


def _vector(shape: tuple[int, ...], bad_entry: Any):
    a = np.zeros(shape, np.float32) + 0.25
    if a.size:
        a.flat[0] = bad_entry
    return a


def array_bad(shape: tuple[int, ...], entries: bool = True):
    """Arrays that are not a finite float array of ``shape``: other shapes, empty, other dtypes,
    NaN/inf entries (``entries``), not arrays at all."""
    wrong_shapes = {(), (0,), (*shape[:-1], shape[-1] + 1), (*shape, 1), (1, *shape), (0, *shape[1:])}
    wrong_shapes.discard(shape)
    pieces = [
        st.sampled_from(sorted(wrong_shapes, key=str)).map(lambda s: np.full(s, 0.5, np.float32)),
        st.sampled_from(["int32", "bool", "complex64", "uint8"]).map(lambda d: np.ones(shape, d)),
        st.sampled_from([["a"] * shape[-1] if shape else "a", None, object()]),
    ]
    if entries:
        pieces.append(st.sampled_from([math.nan, math.inf, -math.inf]).map(lambda v: _vector(shape, v)))
    return st.one_of(*pieces)


# ---------------------------------------------------------------------------------------
# search: Config, init, default_params, ask, tell of every registered method


def _search():
    from mpjax.search import base

    return base


@functools.cache
def _method_setup(name: str):
    """(method, config, params, state, samples) at n = N, one compiled ask per method."""
    base = _search()
    method = base.METHODS.get(name)
    config = method.config(n=N, popsize=POPSIZE)
    params = method.default_params(config)
    state = method.init(jax.random.PRNGKey(0), jnp.full((N,), 0.5), config, params)
    samples, state = method.ask(jax.random.PRNGKey(1), state, config, params)
    return method, config, params, state, samples


def search_cases():
    base = _search()
    names = tuple(base.METHODS.names())
    fitness = tuple(n for n in names if base.METHODS.get(n).evaluation is base.Evaluation.FITNESS)

    def config_case(name, field, value):
        method = base.METHODS.get(name)
        kwargs = {"n": N, "popsize": POPSIZE, field: value}
        return ApiCase(f"{name}.Config({field}={value!r})", lambda: method.config(**kwargs), (field,), lambda r: ())

    def init_case(name, mean):
        method, config, params, _, _ = _method_setup(name)
        return ApiCase(
            f"{name}.init(mean={_short(mean)})",
            lambda: method.init(jax.random.PRNGKey(0), mean, config, params),
            ("mean",),
            method.center,  # (a fresh state may hold sentinels: PGPE's baseline is inf before a tell)
        )

    def params_case(name, field, value):
        method, config, _, _, _ = _method_setup(name)

        def call():
            params = method.default_params(config, **{field: value})
            state = method.init(jax.random.PRNGKey(0), jnp.full((N,), 0.5), config, params)
            samples, state = method.ask(jax.random.PRNGKey(1), state, config, params)
            if method.evaluation is base.Evaluation.FITNESS:
                state, _ = method.tell(state, samples, jnp.sum(samples**2, axis=1), config, params)
            return state

        return ApiCase(f"{name}.default_params({field}={value!r})", call, (field,))

    def tell_case(name, which, value):
        method, config, params, state, samples = _method_setup(name)
        fitness = jnp.sum(samples**2, axis=1)
        args = {"samples": samples, "fitness": fitness, which: value}

        def call():
            return method.tell(state, args["samples"], args["fitness"], config, params)[0]

        return ApiCase(f"{name}.tell({which}={_short(value)})", call, (which,))

    def param_fields(name):
        params = _method_setup(name)[2]
        return tuple(f.name for f in dataclasses.fields(params))

    config_bad = st.one_of(
        st.integers(-(10**6), 1), st.sampled_from([True, False, 2.5, "3", None, math.nan, math.inf, -0.0])
    )
    fitness_bad = st.one_of(
        array_bad((POPSIZE,), entries=False),
        # costs up to 1e30: nearer float32's limit (1e38) RWR's and PGPE's normalisations overflow
        # (issue 26 item 3, overflow injection, not this fuzz)
        st.sampled_from([math.nan, math.inf, -math.inf, 1e30, -1e30]).flatmap(
            lambda v: st.integers(1, POPSIZE).map(lambda k: np.where(np.arange(POPSIZE) < k, v, 1.0).astype(np.float32))
        ),
    )
    samples_bad = array_bad((POPSIZE, N))
    return st.one_of(
        st.tuples(st.sampled_from(names), st.sampled_from(["n", "popsize"]), config_bad).map(lambda a: config_case(*a)),
        st.tuples(st.sampled_from(names), array_bad((N,))).map(lambda a: init_case(*a)),
        st.sampled_from(names).flatmap(
            lambda name: st.tuples(st.just(name), st.sampled_from(param_fields(name)), SCALAR_BAD).map(
                lambda a: params_case(*a)
            )
        ),
        st.tuples(st.sampled_from(fitness), st.just("fitness"), fitness_bad).map(lambda a: tell_case(*a)),
        st.tuples(st.sampled_from(fitness), st.just("samples"), samples_bad).map(lambda a: tell_case(*a)),
    )


def _short(value: Any) -> str:
    if isinstance(value, np.ndarray | jax.Array):
        return f"array{tuple(value.shape)}:{value.dtype}:{np.asarray(value).ravel()[:3].tolist()}"
    return repr(value)[:60]


# ---------------------------------------------------------------------------------------
# AICO: a 4-step double integrator


T_PLAN = 4


def _double_integrator(x, u):
    return jnp.stack([x[1], u[0]])


@functools.cache
def _aico_base():
    from mpjax.planning import aico

    dynamics = aico.euler(_double_integrator, 0.1)
    x0 = jnp.zeros((2,))
    states = jnp.linspace(jnp.zeros(2), jnp.array([1.0, 0.0]), T_PLAN + 1)
    controls = jnp.zeros((T_PLAN, 1))
    return aico, dynamics, x0, states, controls


@functools.cache
def _quadratic_cost(state_weight: float, control_weight: float):
    """c(x, u, t) = w_x ‖x_T − (1, 0)‖² at the end, w_u ‖u‖² before (one function per weight pair,
    cached: solve compiles once per distinct cost)."""

    def cost(x, u, t):
        final = jnp.where(t == T_PLAN, state_weight * jnp.sum((x - jnp.array([1.0, 0.0])) ** 2), 0.0)
        return final + control_weight * jnp.sum(u**2)

    return cost


def _plan_arrays(plan):
    return (plan.states, plan.controls, plan.executed_states, plan.executed_controls, plan.cost)


def aico_cases():
    aico, dynamics, x0, states, controls = _aico_base()
    config = aico.Config(max_iterations=5)
    cost = _quadratic_cost(1e3, 1.0)

    def solve_case(label, names, **over):
        args = {"x0": x0, "states": states, "controls": controls}
        args.update({k: v for k, v in over.items() if k in args})
        params_kwargs = over.get("params", {})
        limits_kwargs = over.get("limits")
        use_cost = over.get("cost", cost)
        cfg_kwargs = over.get("config")

        def call():
            cfg = config if cfg_kwargs is None else aico.Config(**cfg_kwargs)
            params = aico.default_params(2, **params_kwargs)
            limits = None if limits_kwargs is None else aico.make_limits(2, 1, **limits_kwargs)
            return aico.solve(cfg, params, dynamics, use_cost, args["x0"], args["states"], args["controls"], limits)

        return ApiCase(f"aico.solve({label})", call, names, _plan_arrays)

    bad_weights = st.sampled_from([(-1.0, 1.0), (1e3, -1.0), (0.0, 0.0), (1e3, 0.0), (-1e3, -1.0)])
    return st.one_of(
        array_bad((2,)).map(lambda v: solve_case(f"x0={_short(v)}", ("x0",), x0=v)),
        array_bad((T_PLAN + 1, 2)).map(lambda v: solve_case(f"states={_short(v)}", ("states",), states=v)),
        array_bad((T_PLAN, 1)).map(lambda v: solve_case(f"controls={_short(v)}", ("controls",), controls=v)),
        st.tuples(st.sampled_from(["damping", "tolerance", "planning_noise"]), SCALAR_BAD).map(
            lambda kv: solve_case(f"{kv[0]}={kv[1]!r}", (kv[0],), params={kv[0]: kv[1]})
        ),
        st.tuples(st.sampled_from(["u_low", "u_high", "x_low", "x_high", "u_weight", "x_weight"]), SCALAR_BAD).map(
            lambda kv: solve_case(f"limits {kv[0]}={kv[1]!r}", (kv[0],), limits={kv[0]: kv[1]})
        ),
        st.sampled_from([-1, 0, 2.5, True, "5", None]).map(
            lambda v: solve_case(f"max_iterations={v!r}", ("max_iterations",), config={"max_iterations": v})
        ),
        bad_weights.map(lambda w: solve_case(f"non-PSD cost weights {w}", ("cost",), cost=_quadratic_cost(*w))),
    )


# ---------------------------------------------------------------------------------------
# GP: Config, make_params, condition, fit (d = 2, capacity 4)


@functools.cache
def _gp_base():
    from mpjax.regression import gp

    config = gp.Config(n_dims=2, capacity=4)
    params = gp.make_params(2, lengthscale=0.5)
    x = jnp.array([[0.0, 0.0], [0.5, 0.1], [1.0, 0.3]])
    y = jnp.array([0.1, 0.4, 0.2])
    return gp, config, params, x, y


def _gp_state(state):
    return (state.chol, state.alpha, state.white, state.params)


def gp_cases():
    gp, config, params, x, y = _gp_base()
    fit_config = gp.FitConfig(method="adam", steps=3)

    def config_case(field, value):
        kwargs = {"n_dims": 2, "capacity": 4, field: value}
        return ApiCase(f"gp.Config({field}={value!r})", lambda: gp.Config(**kwargs), (field,), lambda r: ())

    def params_case(field, value):
        return ApiCase(
            f"gp.make_params({field}={value!r})",
            lambda: gp.condition(config, gp.make_params(2, **{field: value}), x, y),
            (field,),
            _gp_state,
        )

    def condition_case(which, value):
        args = {"x": x, "y": y, which: value}
        return ApiCase(
            f"gp.condition({which}={_short(value)})",
            lambda: gp.condition(config, params, args["x"], args["y"]),
            (which,),
            _gp_state,
        )

    def count_case(value):
        return ApiCase(
            f"gp.condition(count={value!r})", lambda: gp.condition(config, params, x, y, value), ("count",), _gp_state
        )

    def fit_config_case(field, value):
        return ApiCase(
            f"gp.FitConfig({field}={value!r})", lambda: gp.FitConfig(**{field: value}), (field,), lambda r: ()
        )

    def fit_case(label, xs, ys):
        def call():
            state, metrics = gp.fit(config, fit_config, gp.condition(config, params, xs, ys))
            return state, metrics["lml_best"]

        return ApiCase(f"gp.fit({label})", call, ("x", "y"), lambda r: (_gp_state(r[0]), r[1]))

    near = st.sampled_from([0.0, 1e-8, 1e-4])
    return st.one_of(
        st.tuples(
            st.sampled_from(["n_dims", "capacity"]),
            st.one_of(st.integers(-5, 0), st.sampled_from([True, 2.5, "3", None])),
        ).map(lambda a: config_case(*a)),
        st.sampled_from([(), (-1.0,), (math.nan,), (0.0, -1.0), [0.0], (1e-3, 1e-5), "x"]).map(
            lambda v: config_case("jitters", v)
        ),
        st.tuples(st.sampled_from(["signal_var", "lengthscale", "noise_var", "mean"]), SCALAR_BAD).map(
            lambda a: params_case(*a)
        ),
        st.tuples(st.just("x"), array_bad((3, 2))).map(lambda a: condition_case(*a)),
        st.tuples(st.just("y"), array_bad((3,))).map(lambda a: condition_case(*a)),
        st.sampled_from([-1, 4, 5, 1.5, math.nan, (1, 2), "2"]).map(count_case),
        st.tuples(
            st.sampled_from(["steps", "learning_rate", "gtol", "memory", "signal_var_bounds", "method"]),
            st.one_of(SCALAR_BAD, st.sampled_from([(1.0, 0.5), (0.0, 1.0), (-1.0, 1.0), "newton", 0])),
        ).map(lambda a: fit_config_case(*a)),
        near.map(
            lambda eps: fit_case(f"duplicate inputs {eps} apart", jnp.array([[0.0, 0.0], [eps, 0.0], [0.0, eps]]), y)
        ),
        st.sampled_from([1e6, -1e6, 1e-12]).map(lambda s: fit_case(f"targets scaled {s}", x, y * s)),
    )


# ---------------------------------------------------------------------------------------
# LWR: make_params, fit (d = 2, 5 samples, 2 queries)


@functools.cache
def _lwr_base():
    from mpjax.regression import lwr

    config = lwr.Config(n_inputs=2)
    params = lwr.default_params(config, bandwidth=0.5)
    x = jnp.array([[0.0, 0.0], [0.5, 0.1], [1.0, 0.3], [0.2, 0.9], [0.7, 0.7]])
    y = jnp.sum(x, axis=1)
    queries = jnp.array([[0.3, 0.3], [0.6, 0.2]])
    return lwr, config, params, x, y, queries


def lwr_cases():
    lwr, config, params, x, y, queries = _lwr_base()

    def fit_case(label, names, **over):
        args = {"x": x, "y": y, "queries": queries, "weights": None, **over}
        return ApiCase(
            f"lwr.fit({label})",
            lambda: lwr.fit(config, params, args["x"], args["y"], args["queries"], args["weights"]),
            names,
        )

    def metric_case(metric, ridge=1e-6):
        return ApiCase(
            f"lwr.make_params(metric={_short(np.asarray(metric))}, ridge={ridge!r})",
            lambda: lwr.fit(config, lwr.make_params(config, metric, ridge), x, y, queries),
            ("metric", "ridge"),
        )

    non_psd = st.sampled_from(
        [
            np.array([[1.0, 2.0], [2.0, 1.0]]),
            np.array([[1.0, 0.5], [0.0, 1.0]]),
            np.array([[-1.0, 0.0], [0.0, 1.0]]),
            np.zeros((2, 2)),
        ]
    )
    return st.one_of(
        non_psd.map(metric_case),
        st.sampled_from([0.0, -1.0, math.nan, math.inf]).map(lambda v: metric_case(np.array([v, 1.0]))),
        st.sampled_from([-1.0, math.nan, math.inf]).map(lambda r: metric_case(np.array([4.0, 4.0]), r)),
        st.sampled_from([0.0, -1.0, math.nan, math.inf]).map(
            lambda b: ApiCase(
                f"lwr.default_params(bandwidth={b!r})", lambda: lwr.default_params(config, bandwidth=b), ("bandwidth",)
            )
        ),
        array_bad((5, 2), entries=False).map(lambda v: fit_case(f"x={_short(v)}", ("x",), x=v)),
        array_bad((5,), entries=False).map(lambda v: fit_case(f"y={_short(v)}", ("y",), y=v)),
        # (a NaN query gives a NaN row, the others unchanged: lwr's documented, tested behaviour)
        array_bad((2, 2), entries=False).map(lambda v: fit_case(f"queries={_short(v)}", ("queries",), queries=v)),
        st.sampled_from([np.full((5,), -1.0), np.zeros(5), np.ones(4), np.full((5,), np.nan)]).map(
            lambda w: fit_case(f"weights={_short(w)}", ("weights",), weights=w)
        ),
    )


# ---------------------------------------------------------------------------------------
# rollout: keys, episode counts, record, a policy with the wrong action shape


@functools.cache
def _rollout_base():
    from mpjax import policies
    from mpjax import rollout as ro
    from tasks import registry

    task = registry.make("pendulum-swingup", horizon=2)
    policy, params = policies.builtin("zero", task)
    return ro, task, policy, params


def _bad_policy(params, obs, t, key):
    return jnp.zeros((3,))


def rollout_cases():
    ro, task, policy, params = _rollout_base()
    keys = ro.episode_keys(jax.random.PRNGKey(0), 2)

    def batch_case(label, names, keys=keys, record="summary", policy=policy):
        return ApiCase(
            f"rollout_batch({label})",
            lambda: ro.rollout_batch(keys, task, policy, params, record=record),
            names,
            lambda out: (out.episode_return,),
        )

    return st.one_of(
        st.sampled_from([0, -1, 2.5, True, "2", None, 2**40]).map(
            lambda n: ApiCase(
                f"episode_keys(n={n!r})", lambda: ro.episode_keys(jax.random.PRNGKey(0), n), ("n",), lambda r: ()
            )
        ),
        st.sampled_from(
            [
                np.zeros((0, 2), np.uint32),
                np.zeros((2,), np.uint32),
                np.zeros((2, 3), np.uint32),
                np.zeros((2, 2), np.float32),
                "k",
            ]
        ).map(lambda k: batch_case(f"keys={_short(k)}", ("keys", "key"), keys=k)),
        st.sampled_from(["", "everything", None, 1]).map(lambda r: batch_case(f"record={r!r}", ("record",), record=r)),
        st.just(batch_case("policy returning (3,)", ("action",), policy=_bad_policy)),
    )


# ---------------------------------------------------------------------------------------
# DMP: durations and sizes


def dmp_cases():
    from mpjax.primitives import dmp

    config = dmp.Config(n_dims=1, n_basis=5, n_steps=20, dt=0.05)

    def tau_case(tau):
        return ApiCase(
            f"dmp.make_params(tau={tau!r})",
            lambda: dmp.rollout(config, dmp.make_params(config, jnp.zeros((1, 5)), 0.0, 1.0, tau=tau)),
            ("tau",),
        )

    def config_case(field, value):
        kwargs = {"n_dims": 1, "n_basis": 5, field: value}
        return ApiCase(f"dmp.Config({field}={value!r})", lambda: dmp.Config(**kwargs), (field,), lambda r: ())

    return st.one_of(
        # τ = 1e-9 (a movement shorter than one step) gives NaN: τ → tiny is issue 26 item 6, left there
        st.sampled_from([0.0, -1.0, -1e-9, math.nan, math.inf, 1e9, "x", None]).map(tau_case),
        st.tuples(
            st.sampled_from(["dt", "alpha_z", "alpha_x", "phase_end", "overlap", "n_steps", "n_basis", "n_dims"]),
            st.one_of(FLOAT_BAD, st.sampled_from([True, "x", None, 1])),
        ).map(lambda a: config_case(*a)),
        array_bad((1, 5)).map(
            lambda w: ApiCase(
                f"dmp.make_params(weights={_short(w)})",
                lambda: dmp.rollout(config, dmp.make_params(config, w, 0.0, 1.0)),
                ("weights",),
            )
        ),
    )


def targets() -> dict[str, Any]:
    """Strategy per fuzz target."""
    return {
        "api.search": search_cases(),
        "api.aico": aico_cases(),
        "api.gp": gp_cases(),
        "api.lwr": lwr_cases(),
        "api.rollout": rollout_cases(),
        "api.dmp": dmp_cases(),
    }
