"""Shared pieces of the search methods: config validation, optax steps, small numerics.

Private to :mod:`mpjax.search`; the methods' modules document what they use from here.

* ``check_*``: Python-time validation that raises ``ValueError`` naming the argument, its
  value and what is allowed (DESIGN.md rule 8). Checks of Params values run only when the
  value is concrete (a traced value under ``jit``/``vmap`` cannot be inspected).
* :func:`optimizer`: the optax transformation of a gradient method. ``"sgd"`` is the texts'
  plain step w ← w − α g (thesis Sec. 9.2.1, 9.3.1.1); ``"adam"`` is offered for badly scaled
  problems. The learning rate may be a traced Params value: the optax state does not depend
  on it, so ``init`` builds the state and every ``tell`` rebuilds the (stateless) transformation.
"""

from __future__ import annotations

import math
from typing import Any

import jax
import jax.numpy as jnp
import optax
from jax.typing import ArrayLike, DTypeLike

from mpjax import _checks
from mpjax._linalg import jittered_cholesky as cholesky
from mpjax._struct import pytree_dataclass
from mpjax.types import Key, PyTree

OPTIMIZERS = ("sgd", "adam")


@pytree_dataclass
class GaussianState:
    """A full-covariance Gaussian search distribution (CEM, RWR).

    Attributes: mean (n,), cov (n, n) Σ, chol (n, n) its Cholesky factor L, generation () int32 k.
    """

    mean: jax.Array
    cov: jax.Array
    chol: jax.Array
    generation: jax.Array


def isotropic_gaussian(mean: jax.Array, sigma0: ArrayLike) -> GaussianState:
    """The start distribution N(mean, σ₀² I) at generation 0 (σ₀ a scalar)."""
    sigma0 = jnp.asarray(sigma0, mean.dtype)
    if sigma0.shape != ():
        raise ValueError(f"params.sigma0 has shape {sigma0.shape}; expected () (one σ₀ for every coordinate)")
    eye = jnp.eye(mean.shape[0], dtype=mean.dtype)
    return GaussianState(mean=mean, cov=sigma0**2 * eye, chol=sigma0 * eye, generation=jnp.zeros((), jnp.int32))


def sample_gaussian(key: Key, state: GaussianState, popsize: int) -> jax.Array:
    """λ samples m + L z, z ~ N(0, I): (popsize, n)."""
    z = jax.random.normal(key, (popsize, state.mean.shape[0]), state.mean.dtype)
    return state.mean[None, :] + z @ state.chol.T


def refit_gaussian(state: GaussianState, mean: jax.Array, cov: jax.Array) -> GaussianState:
    """The next generation's distribution N(mean, cov) (its factor recomputed)."""
    return GaussianState(mean=mean, cov=cov, chol=cholesky(cov), generation=state.generation + 1)


def gaussian_spread(state: GaussianState) -> jax.Array:
    """(n,) √diag Σ, the search scale of each coordinate (the ``tolx`` stopping test)."""
    return jnp.sqrt(jnp.diag(state.cov))


def gaussian_condition(state: GaussianState) -> jax.Array:
    """() condition number of Σ (the ``max_condition`` stopping test)."""
    eig = jnp.linalg.eigvalsh(state.cov)
    return jnp.max(eig) / jnp.maximum(jnp.min(eig), jnp.finfo(eig.dtype).tiny)


def check_int(where: str, name: str, value: Any, minimum: int) -> None:
    """``ValueError`` unless ``value`` is an integer ≥ ``minimum`` (message ``where.name=...``)."""
    _checks.check_int(f"{where}.{name}", value, minimum)


def check_choice(where: str, name: str, value: Any, allowed: tuple) -> None:
    """``ValueError`` unless ``value`` is one of ``allowed``."""
    _checks.check_choice(f"{where}.{name}", value, allowed)


def check_bool(where: str, name: str, value: Any) -> None:
    _checks.check_bool(f"{where}.{name}", value)


# checks of (possibly traced) Params values: skipped under jit/vmap
check_positive = _checks.check_positive
check_nonnegative = _checks.check_nonnegative
check_interval = _checks.check_interval


def check_mean(mean: ArrayLike, n: int) -> jax.Array:
    """The initial mean as a float array of shape (n,), finite where concrete, or ``ValueError``."""
    mean = _checks.real_array("mean", mean)
    if tuple(mean.shape) != (n,):
        raise ValueError(f"mean has shape {tuple(mean.shape)}; expected (n={n},)")
    _checks.check_finite("mean", mean)  # a NaN mean would sample NaN forever
    if not jnp.issubdtype(mean.dtype, jnp.floating):
        mean = mean.astype(jnp.result_type(float))
    return mean


def float_params(params: PyTree, dtype: DTypeLike) -> PyTree:
    """Cast the floating leaves of a Params pytree to ``dtype`` (the state's)."""
    return jax.tree.map(
        lambda v: jnp.asarray(v).astype(dtype) if jnp.issubdtype(jnp.asarray(v).dtype, jnp.floating) else v, params
    )


def scalar(value: ArrayLike, dtype: DTypeLike | None = None) -> jax.Array:
    return jnp.asarray(value, dtype=jnp.result_type(float) if dtype is None else dtype)


def default_popsize(n: int) -> int:
    """4 + ⌊3 ln n⌋ (Hansen's CMA-ES rule), the base of several defaults."""
    return 4 + int(3 * math.log(n))


def optimizer(name: str, learning_rate: jax.Array | float) -> optax.GradientTransformation:
    """The optax transformation ``name`` (one of :data:`OPTIMIZERS`) descending a cost gradient."""
    if name == "sgd":
        return optax.sgd(learning_rate)
    return optax.adam(learning_rate)


def descend(
    name: str, learning_rate: jax.Array | float, grad: jax.Array, opt_state: PyTree, x: jax.Array
) -> tuple[jax.Array, PyTree, jax.Array]:
    """One optax step on a cost gradient: returns (x_new, opt_state_new, step)."""
    updates, opt_state = optimizer(name, learning_rate).update(grad, opt_state, x)
    return x + updates, opt_state, updates


def finite_or_zero(x: jax.Array) -> jax.Array:
    return jnp.where(jnp.isfinite(x), x, jnp.zeros_like(x))


# costs above this magnitude are scaled down (by a power of two) before they are added or
# subtracted: 2¹⁰⁰ leaves float32 (max ≈ 2¹²⁸) room for sums of 2²⁷ terms and products with
# temperatures up to 2²⁷ without overflow
SAFE_MAGNITUDE = 2.0**100


def overflow_scale(*values: jax.Array, limit: float = SAFE_MAGNITUDE) -> jax.Array:
    """() a power of two s with every finite ``|v| / s`` ≤ ``limit`` (2¹⁰⁰: :data:`SAFE_MAGNITUDE`;
    2⁵⁰ before squaring); 1 unless some value is larger. Dividing by it is exact, so ratios and
    ranks of the scaled values are those of the originals: costs near the float range's end
    (1e38 in float32, where ``c − c'`` or ``β c`` would overflow to inf) then give the
    normalised updates they give at any scale."""
    big = jnp.zeros((), values[0].dtype)
    for v in values:
        v = jnp.asarray(v, values[0].dtype)
        big = jnp.maximum(big, jnp.max(jnp.where(jnp.isfinite(v), jnp.abs(v), 0.0), initial=0.0))
    exponent = jnp.ceil(jnp.log2(jnp.maximum(big, limit) / limit)).astype(jnp.int32)
    return jnp.ldexp(jnp.ones((), big.dtype), exponent)


def minmax_scale(x: jax.Array, axis: int, mask: jax.Array | None = None) -> tuple[jax.Array, jax.Array]:
    """(x − min) and (max − min) along ``axis`` over the entries where ``mask`` holds, both divided
    by :func:`overflow_scale` of x (1 unless |x| > 2¹⁰⁰): callers use their ratio, which the
    exact power-of-two scaling leaves unchanged, and 3e38 − (−3e38) no longer overflows."""
    if mask is None:
        mask = jnp.ones(x.shape, bool)
    x = x / overflow_scale(jnp.where(mask, x, 0.0))
    lo = jnp.min(jnp.where(mask, x, jnp.inf), axis=axis, keepdims=True)
    hi = jnp.max(jnp.where(mask, x, -jnp.inf), axis=axis, keepdims=True)
    lo = jnp.where(jnp.isfinite(lo), lo, 0.0)
    hi = jnp.where(jnp.isfinite(hi), hi, lo)
    return jnp.where(mask, x - lo, 0.0), hi - lo
