"""evosax strategies behind mpjax's search protocol (:mod:`mpjax.search.base`).

    from mpjax.search import base, evosax_adapter
    config = evosax_adapter.Config(n=10, popsize=16, strategy="SNES")
    params = evosax_adapter.default_params(config, sigma0=0.5)
    result = base.minimize(key, evosax_adapter.METHOD, f, x0, config, params)

Any distribution-based strategy of ``evosax.algorithms`` (``CMA_ES``, ``SNES``, ``Sep_CMA_ES``,
``xNES``, ``PGPE``, ``Open_ES``, ...) then runs through the same drivers as mpjax's own methods
(:func:`~mpjax.search.base.run`, :func:`~mpjax.search.base.minimize`,
:func:`~mpjax.search.base.generation`, vmapped over keys for independent runs), with the base's
box repair, non-finite hygiene (evosax sees the sanitised costs) and best-so-far record.

Mapping (n the dimension, λ the population size):

* ``Config(n, popsize, strategy, options)`` is static; the evosax strategy object is built once
  per config (:func:`strategy`) as ``cls(population_size=popsize, solution=zeros(n), **options)``,
  so samples are flat (λ, n) vectors; ``options`` holds the constructor's further arguments as
  (name, value) pairs (e.g. Open_ES's ``std_schedule`` and ``optimizer``, SV_CMA_ES's
  ``num_populations``).
* ``Params(sigma0)``: evosax's ``std_init`` where the strategy has one (CMA_ES, SNES, xNES,
  Sep_CMA_ES, PGPE, ARS, MA_ES, ...; every other evosax hyperparameter keeps the strategy's
  default). Strategies whose initial scale is a constructor argument instead (Open_ES,
  GuidedES, ESMC, ...) take it through ``options``, and refuse a concrete ``sigma0`` ≠ 1 rather
  than ignore it.
* ``State(mean (n,), generation (), key, inner)``: ``inner`` is evosax's state; ``mean`` mirrors
  ``inner.mean`` (what :func:`center` returns); ``key`` is drawn in ``ask`` for evosax's ``tell``
  (the protocol's ``tell`` takes no key, evosax's does).
* Costs are minimised by both libraries (evosax minimises fitness), so no sign flips.

evosax is an optional dependency (``pip install evosax``; the ``test`` and ``bench`` extras
carry it): it is imported on first use, with an ``ImportError`` saying how to install it.
:data:`METHOD` is not registered in :data:`~mpjax.search.base.METHODS`: that registry holds
mpjax's own methods, which the shared tests iterate and which must run without evosax.

Reference: R. T. Lange, "evosax: JAX-based Evolution Strategies", GECCO 2023 companion.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any

import jax
import jax.numpy as jnp
from jax.typing import ArrayLike

from mpjax._struct import config_dataclass, pytree_dataclass
from mpjax.search import _common, base
from mpjax.types import Key, Metrics

NAME = "evosax"


def _algorithms() -> Any:
    """``evosax.algorithms``, or an ImportError that says how to get it."""
    try:
        import evosax.algorithms as algorithms
    except ImportError as err:  # pragma: no cover - exercised only where evosax is absent
        raise ImportError(
            "mpjax.search.evosax_adapter needs evosax (pip install 'evosax>=0.3.2', or mpjax's test/bench extra)"
        ) from err
    return algorithms


def strategies() -> tuple[str, ...]:
    """Names of evosax's distribution-based strategies (those with a search mean)."""
    algorithms = _algorithms()
    return tuple(sorted(n for n in algorithms.distribution_based_algorithms if hasattr(algorithms, n)))


@config_dataclass
class Config:
    """Static sizes: dimension ``n``, population size ``popsize`` (λ), evosax ``strategy`` name."""

    n: int
    popsize: int
    strategy: str = "CMA_ES"
    options: tuple[tuple[str, Any], ...] = ()

    def __post_init__(self) -> None:
        _common.check_int("evosax_adapter.Config", "n", self.n, 1)
        _common.check_int("evosax_adapter.Config", "popsize", self.popsize, 2)
        object.__setattr__(self, "n", int(self.n))
        object.__setattr__(self, "popsize", int(self.popsize))
        if not (
            isinstance(self.options, tuple)
            and all(isinstance(o, tuple) and len(o) == 2 and isinstance(o[0], str) for o in self.options)
        ):
            raise ValueError(
                f"evosax_adapter.Config.options={self.options!r} must be a tuple of (name, value) pairs "
                "(the strategy constructor's keyword arguments)"
            )
        names = strategies()  # imports evosax: a config names a strategy only where evosax is
        if self.strategy not in names:
            raise ValueError(
                f"evosax_adapter.Config.strategy={self.strategy!r} is not known; allowed: {', '.join(names)}"
            )


@pytree_dataclass
class Params:
    """Hyperparameters: ``sigma0`` () the initial standard deviation (evosax's ``std_init``)."""

    sigma0: jax.Array


@pytree_dataclass
class State:
    """``mean`` (n,), ``generation`` () int32, ``key`` for evosax's tell, ``inner`` evosax's state."""

    mean: jax.Array
    generation: jax.Array
    key: jax.Array
    inner: Any


@functools.cache
def strategy(config: Config) -> Any:
    """The evosax strategy object of ``config`` (one per config: jit treats it as static)."""
    cls = getattr(_algorithms(), config.strategy)
    # evosax computes arrays in __init__ and default_params (cached here): build them as
    # concrete values even when first asked for inside a trace, or they would leak its tracers
    with jax.ensure_compile_time_eval():
        return cls(population_size=config.popsize, solution=jnp.zeros((config.n,), jnp.float32), **dict(config.options))


@functools.cache
def _default_inner_params(config: Config) -> Any:
    with jax.ensure_compile_time_eval(), _evosax_numerics():
        return strategy(config).default_params


def default_params(config: Config, **overrides: ArrayLike) -> Params:
    """σ₀ = 1 (evosax's own default ``std_init``); ``overrides`` replace fields."""
    del config
    return base.params_with(Params(sigma0=_common.scalar(1.0)), **overrides)


def _evosax_numerics() -> Any:
    """evosax broadcasts implicitly (a (n,) mean plus (λ, n) noise): allow NumPy rank promotion
    inside its calls, which strict callers (this project's tests) otherwise turn into errors."""
    return jax.numpy_rank_promotion("allow")


def _has_std_init(config: Config) -> bool:
    return hasattr(_default_inner_params(config), "std_init")


def _evosax_params(config: Config, params: Params, dtype: Any) -> Any:
    inner = _default_inner_params(config)
    if _has_std_init(config):
        inner = inner.replace(std_init=jnp.asarray(params.sigma0, dtype))
    return _common.float_params(inner, dtype)


def start(key: Key, mean: jax.Array, config: Config, params: Params) -> State:
    """evosax's ``init`` at ``mean`` (n,) with ``std_init = σ₀``.

    Raises:
      ValueError: σ₀ not positive, or a concrete σ₀ ≠ 1 for a strategy without ``std_init``.
    """
    base.check_sigma(params.sigma0)
    if not _has_std_init(config) and not isinstance(params.sigma0, jax.core.Tracer) and float(params.sigma0) != 1.0:
        raise ValueError(
            f"params.sigma0={float(params.sigma0)} cannot be applied: evosax's {config.strategy} has no std_init; "
            "pass its initial scale as a constructor argument in Config.options (e.g. std_schedule for Open_ES)"
        )
    init_key, next_key = jax.random.split(key)
    es = strategy(config)
    with _evosax_numerics():
        inner = es.init(init_key, mean, _evosax_params(config, params, mean.dtype))
    return State(mean=mean, generation=jnp.zeros((), jnp.int32), key=next_key, inner=inner)


def ask(key: Key, state: State, config: Config, params: Params) -> tuple[jax.Array, State]:
    """evosax's ``ask``: samples (λ, n); keeps a key for the coming ``tell``."""
    ask_key, tell_key = jax.random.split(key)
    dtype = state.mean.dtype
    with _evosax_numerics():
        samples, inner = strategy(config).ask(ask_key, state.inner, _evosax_params(config, params, dtype))
    return samples.astype(dtype), dataclasses.replace(state, key=tell_key, inner=inner)


def update(
    state: State, samples: jax.Array, told: base.Fitness, config: Config, params: Params
) -> tuple[State, Metrics]:
    """evosax's ``tell`` with the sanitised costs (λ,); metrics: the mean search scale ``std``."""
    dtype = state.mean.dtype
    with _evosax_numerics():
        es_params = _evosax_params(config, params, dtype)
        inner, _ = strategy(config).tell(state.key, samples, told.clean, state.inner, es_params)
    std = getattr(inner, "std", jnp.zeros((), dtype))
    return dataclasses.replace(state, mean=inner.mean.astype(dtype), inner=inner), {"std": jnp.mean(std).astype(dtype)}


def center(state: State) -> jax.Array:
    """The strategy's mean (n,)."""
    return state.mean


# Not registered in METHODS (module docstring); the strategy is the config's, so one Method serves all.
METHOD = base.Method(
    name=NAME,
    config=Config,
    default_params=default_params,
    start=start,
    ask=ask,
    update=update,
    center=center,
)


__all__ = [
    "METHOD",
    "Config",
    "Params",
    "State",
    "ask",
    "center",
    "default_params",
    "start",
    "strategies",
    "strategy",
    "update",
]
