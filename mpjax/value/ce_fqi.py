"""Cross-entropy fitted Q-iteration: the CE max and the CE-Tree / CE-LWR / CE-Net baselines of thesis Ch. 4.

The baselines of LAWER (thesis §4.5) are classic fitted Q-iteration (FQI, Eq. 4.1) with a
continuous action space: the greedy value V_k(s') = max_a' Q_k(s', a') is found by
cross-entropy (CE) optimisation over the action box, and Q is regressed with one of three
regressors: Extra-Trees (CE-Tree; Ernst et al. 2005), a 2×10 MLP trained by Rprop (CE-Net;
Riedmiller 2005) and the LWR Q-function of LAWER (CE-LWR, Eq. 4.15).

Notation (N transitions, ds state size, da action size, M states to maximise at):

  H = {(s_i, a_i, r_i, s'_i)}     transitions (:class:`mpjax.value.fqi.Transitions`)
  x = [s, a] ∈ ℝ^{ds+da}          regression input of Q
  Q̃_{k+1}(i) = r_i + γ_i max_a' Q_k(s'_i, a')          (thesis Eq. 4.1; γ_i from fqi.discount_factors)
  Q_{k+1} = Regress({(x_i, Q̃_{k+1}(i))})                (thesis Eq. 4.2)
  CE max: n_CE samples a^(j) ~ p_t(a), e_CE = round(0.3 n_CE) elites (highest Q), p_{t+1} =
          N(mean(elites), diag(var(elites))), k_CE = 3 iterations, p_0 = U[low, high]
          (thesis §4.5: n_CE = 10 / 25 / 64 for 1 / 2 / 3-D actions, 30 % elite, 3 iterations)
  exploration: a = clip(argmax_CE Q(s, ·) + ε, low, high),  ε ~ N(0, 1.0 I)  (thesis §4.5)

Regressors (thesis §4.5):

* **Tree** — scikit-learn ``ExtraTreesRegressor``: M = 20 trees, K = number of inputs
  (``max_features=None``), n_min = 2 (``min_samples_split=2``). Host only (numpy).
* **LWR** — the local linear model in [1, s, a] with the product kernel
  w_i(s, a) = exp(−(s_i − s)ᵀD(s_i − s)) exp(−(a_i − a)ᵀD_A(a_i − a)) (thesis Eq. 4.15), i.e.
  :mod:`mpjax.regression.lwr` on x = [s, a] with the metric diag(D, D_A) and ridge λ. Memory
  based: "fitting" stores the targets.
* **Net** — an MLP with 2 hidden layers of 10 units, trained full-batch for 600 epochs with
  Rprop (``optax.rprop``) on the mean squared error.

**Chosen** where the texts are silent (spec part 1 §5):

* CE: a diagonal Gaussian; the elite count is round(0.3 n_CE) (3 / 8 / 19); the first sample
  set is uniform in the action box, the next ones are drawn from the Gaussian and clipped to
  the box; the result is the best sample seen in all iterations (argmax and its Q). For
  da > 3 n_CE = 4^da. The CE random numbers inside FQI are common to all iterations (one
  fixed key per FQI run), so the greedy value is a deterministic function of the model.
* CE-Net: tanh hidden units and a linear output; inputs standardised by the valid samples'
  mean and standard deviation, targets likewise (the fit is in standard units, the model
  undoes the scaling); Rprop with optax's defaults (η⁻ = 0.5, η⁺ = 1.2, step sizes in
  [1e-6, 50]) and initial step 0.1 (Riedmiller's Δ₀); the network is re-initialised from the
  same key in every FQI iteration (NFQ trains each Q_k afresh), LeCun-normal weights.
* CE-Tree: ``n_jobs=1`` (a shared 2-core machine), ``random_state`` from the method's seed.
* The same number of FQI iterations L as LAWER on each task.

References: G. Neumann, PhD thesis (TU Graz 2012), Ch. 4, §4.5; D. Ernst, P. Geurts,
L. Wehenkel, "Tree-based batch mode reinforcement learning", JMLR 6 (2005); M. Riedmiller,
"Neural fitted Q iteration", ECML 2005; R. Rubinstein, D. Kroese, "The cross-entropy method"
(2004).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import numpy.typing as npt
import optax
from jax.typing import ArrayLike, DTypeLike

from mpjax._checks import check_choice, check_int, check_interval, check_nonnegative
from mpjax._struct import config_dataclass, pytree_dataclass
from mpjax.regression import lwr
from mpjax.types import Key
from mpjax.value import fqi

# A fitted Q-function: an :class:`LWRQ`, a :class:`NetQ` or, for ``regressor="tree"``, a
# scikit-learn ``ExtraTreesRegressor`` (untyped, hence Any).
QModel = Any

CE_SAMPLES = {1: 10, 2: 25, 3: 64}  # thesis §4.5
REGRESSORS = ("tree", "lwr", "net")


def ce_samples(action_dim: int) -> int:
    """n_CE of thesis §4.5: 10 / 25 / 64 samples for 1 / 2 / 3-D actions (4^da above, chosen)."""
    check_int("action_dim", action_dim, 1)
    return CE_SAMPLES.get(int(action_dim), 4 ** int(action_dim))


@config_dataclass
class CEConfig:
    """Static settings of the cross-entropy max.

    Attributes:
      action_dim: da.
      n_samples: n_CE per iteration; None means :func:`ce_samples` (thesis §4.5).
      elite_fraction: e_CE / n_CE (thesis: 0.3).
      n_iterations: k_CE (thesis: 3).
    """

    action_dim: int
    n_samples: int | None = None
    elite_fraction: float = 0.3
    n_iterations: int = 3

    def __post_init__(self) -> None:
        ce_samples(self.action_dim)
        if self.n_samples is not None:
            check_int("CEConfig.n_samples", self.n_samples, 2)
        if not (0.0 < self.elite_fraction < 1.0):
            raise ValueError(f"CEConfig.elite_fraction={self.elite_fraction!r} must lie in (0, 1)")
        check_int("CEConfig.n_iterations", self.n_iterations, 1)

    @property
    def samples(self) -> int:
        return self.n_samples if self.n_samples is not None else ce_samples(self.action_dim)

    @property
    def elites(self) -> int:
        return max(1, min(self.samples - 1, round(self.elite_fraction * self.samples)))


def _ce(xp, q_fn, uniform, normal, s, low, high, config: CEConfig):
    """Shared CE core for numpy (host) and jax.numpy; ``uniform(t, shape)``/``normal(t, shape)`` sample."""
    m, da, n, e = s.shape[0], config.action_dim, config.samples, config.elites
    best_q = xp.full((m,), -xp.inf, dtype=s.dtype)
    best_a = xp.broadcast_to((low + high) / 2, (m, da)).astype(s.dtype)
    mean: Any = None  # the elites' statistics, from the first iteration on (xp arrays)
    std: Any = None
    lo, hi = low[None, None, :], high[None, None, :]  # explicit ranks (no implicit promotion)
    for t in range(config.n_iterations):
        if t == 0:
            a = lo + (hi - lo) * uniform(t, (m, n, da))  # uniform first sample set (thesis §4.5)
        else:
            a = xp.clip(mean[:, None, :] + std[:, None, :] * normal(t, (m, n, da)), lo, hi)
        a = a.astype(s.dtype)
        s_rep = xp.broadcast_to(s[:, None, :], (m, n, s.shape[1])).reshape(m * n, s.shape[1])
        q = q_fn(s_rep, a.reshape(m * n, da)).reshape(m, n)
        q = xp.where(xp.isfinite(q), q, -xp.inf)  # NaN counts as worst
        order = xp.argsort(-q, axis=1)
        elite = xp.take_along_axis(a, order[:, :e, None], axis=1)  # (m, e, da)
        top_q = xp.take_along_axis(q, order[:, :1], axis=1)[:, 0]
        top_a = elite[:, 0, :]
        better = top_q > best_q
        best_q = xp.where(better, top_q, best_q)
        best_a = xp.where(better[:, None], top_a, best_a)
        mean = elite.mean(axis=1)
        std = elite.std(axis=1) + 1e-6 * (hi - lo)[0]
    return best_a, best_q


def _check_ce(config: CEConfig, s, low, high):
    if not isinstance(config, CEConfig):
        raise ValueError(f"config={config!r} must be a CEConfig")
    if s.ndim != 2:
        raise ValueError(f"s must have shape (M, ds); got {s.shape}")
    for name, v in (("low", low), ("high", high)):
        if v.shape != (config.action_dim,):
            raise ValueError(f"{name} must have shape ({config.action_dim},); got {v.shape}")


def ce_max(
    key: Key, q_fn: Callable, s: jax.Array | np.ndarray, low: jax.Array, high: jax.Array, config: CEConfig
) -> tuple[jax.Array, jax.Array]:
    """max_a Q(s, a) over the box [low, high] by cross-entropy optimisation (JAX, jittable).

    Args:
      key: PRNG key of the CE samples.
      q_fn: ``q_fn(s (K, ds), a (K, da)) -> (K,)`` the Q-function, batched.
      s: (M, ds) states.
      low: (da,) lower action bounds.
      high: (da,) upper action bounds.
      config: :class:`CEConfig` (static).

    Returns:
      ``(a_best (M, da), q_best (M,))``: the best sample seen and its Q (−inf if all were NaN).
    """
    s, low, high = jnp.asarray(s), jnp.asarray(low, s.dtype), jnp.asarray(high, s.dtype)
    _check_ce(config, s, low, high)
    keys = jax.random.split(key, config.n_iterations)
    uniform = lambda t, shape: jax.random.uniform(keys[t], shape, s.dtype)  # noqa: E731
    normal = lambda t, shape: jax.random.normal(keys[t], shape, s.dtype)  # noqa: E731
    return _ce(jnp, q_fn, uniform, normal, s, low, high, config)


def ce_max_host(
    rng: np.random.Generator,
    q_fn: Callable,
    s: npt.ArrayLike,
    low: npt.ArrayLike,
    high: npt.ArrayLike,
    config: CEConfig,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`ce_max` in numpy for host regressors (scikit-learn); ``rng`` a numpy Generator."""
    s = np.asarray(s)
    low, high = np.asarray(low, s.dtype), np.asarray(high, s.dtype)
    _check_ce(config, s, low, high)
    uniform = lambda t, shape: rng.random(shape)  # noqa: E731
    normal = lambda t, shape: rng.standard_normal(shape)  # noqa: E731
    return _ce(np, q_fn, uniform, normal, s, low, high, config)


# ---------------------------------------------------------------------------------------------
# Q regressors


@config_dataclass
class QConfig:
    """Static description of a CE-FQI Q regressor.

    Attributes:
      regressor: ``"tree"``, ``"lwr"`` or ``"net"``.
      state_dim: ds.
      action_dim: da.
      n_trees: Extra-Trees ensemble size M (thesis: 20).
      min_samples_split: Extra-Trees n_min (thesis: 2).
      hidden: hidden-layer widths of the net (thesis: 2 × 10).
      epochs: Rprop epochs per fit (thesis: 600).
      lwr_chunk: query / data chunk of the LWR Q.
    """

    regressor: str
    state_dim: int
    action_dim: int
    n_trees: int = 20
    min_samples_split: int = 2
    hidden: tuple[int, ...] = (10, 10)
    epochs: int = 600
    lwr_chunk: int = 1024

    def __post_init__(self) -> None:
        check_choice("QConfig.regressor", self.regressor, REGRESSORS)
        for name in ("state_dim", "action_dim", "n_trees", "min_samples_split", "epochs", "lwr_chunk"):
            check_int(f"QConfig.{name}", getattr(self, name), 1)
        if not self.hidden or any(not isinstance(h, int) or h < 1 for h in self.hidden):
            raise ValueError(f"QConfig.hidden={self.hidden!r} must be a non-empty tuple of integers >= 1")

    @property
    def n_inputs(self) -> int:
        return self.state_dim + self.action_dim

    @property
    def host(self) -> bool:
        return self.regressor == "tree"

    @property
    def lwr_config(self) -> lwr.Config:
        return lwr.Config(n_inputs=self.n_inputs, query_chunk=self.lwr_chunk, data_chunk=self.lwr_chunk)


@pytree_dataclass
class QParams:
    """Sweepable numbers of a Q regressor.

    Attributes:
      state_metric: (ds,) D of the LWR Q (inverse squared bandwidths).
      action_metric: (da,) D_A of the LWR Q.
      ridge: () LWR ridge λ.
      rprop_step: () Rprop's initial step size Δ₀.
    """

    state_metric: jax.Array
    action_metric: jax.Array
    ridge: jax.Array
    rprop_step: jax.Array


def default_q_params(
    config: QConfig,
    state_metric: ArrayLike | None = None,
    action_metric: ArrayLike | None = None,
    ridge: float = 1e-4,
    dtype: DTypeLike = jnp.float32,
) -> QParams:
    """Params with D, D_A (default identity), ridge λ = 1e-4 and Δ₀ = 0.1."""
    sm = jnp.ones((config.state_dim,), dtype) if state_metric is None else jnp.asarray(state_metric, dtype)
    am = jnp.ones((config.action_dim,), dtype) if action_metric is None else jnp.asarray(action_metric, dtype)
    if sm.shape != (config.state_dim,) or am.shape != (config.action_dim,):
        raise ValueError(
            f"state_metric / action_metric must have shapes ({config.state_dim},) / ({config.action_dim},); "
            f"got {sm.shape} / {am.shape}"
        )
    check_nonnegative("ridge", ridge)
    return QParams(sm, am, jnp.asarray(ridge, dtype), jnp.asarray(0.1, dtype))


@pytree_dataclass
class LWRQ:
    """A memory-based LWR Q-function: inputs x (N, ds+da), targets y (N,), weights (N,) (0 = empty)."""

    x: jax.Array
    y: jax.Array
    weight: jax.Array


@pytree_dataclass
class NetQ:
    """An MLP Q-function with its input / target standardisation (x_mean, x_std (d,), y_mean, y_std ())."""

    layers: Any
    x_mean: jax.Array
    x_std: jax.Array
    y_mean: jax.Array
    y_std: jax.Array


def _mlp(layers, x):
    for w, b in layers[:-1]:
        x = jnp.tanh(x @ w + b[None, :])
    w, b = layers[-1]
    return (x @ w + b[None, :])[..., 0]


def _init_net(config: QConfig, key: Key, dtype):
    sizes = (config.n_inputs, *config.hidden, 1)
    layers = []
    for k, (n_in, n_out) in zip(jax.random.split(key, len(sizes) - 1), itertools.pairwise(sizes), strict=True):
        layers.append(
            (
                jax.random.normal(k, (n_in, n_out), dtype) / jnp.sqrt(jnp.asarray(n_in, dtype)),
                jnp.zeros((n_out,), dtype),
            )
        )
    return layers


def fit_net(key: Key, config: QConfig, params: QParams, x: jax.Array, y: jax.Array, valid: jax.Array) -> NetQ:
    """Train the CE-Net MLP on (x (N, d), y (N,)) over the ``valid`` (N,) samples; Rprop, full batch."""
    dtype = x.dtype
    w = valid.astype(dtype)
    count = jnp.maximum(w.sum(), 1.0)
    x_mean = (x * w[:, None]).sum(0) / count
    x_std = jnp.sqrt((((x - x_mean[None, :]) ** 2) * w[:, None]).sum(0) / count) + 1e-6
    y = jnp.where(valid, y, 0.0)
    y_mean = (y * w).sum() / count
    y_std = jnp.sqrt((((y - y_mean) ** 2) * w).sum() / count) + 1e-6
    xs, ys = (x - x_mean[None, :]) / x_std[None, :], (y - y_mean) / y_std
    xs = jnp.where(valid[:, None], xs, 0.0)

    def loss(layers):
        return (w * (_mlp(layers, xs) - ys) ** 2).sum() / count

    opt = optax.rprop(learning_rate=params.rprop_step)
    layers = _init_net(config, key, dtype)

    def epoch(carry, _):
        layers, state = carry
        grads = jax.grad(loss)(layers)
        updates, state = opt.update(grads, state, layers)
        return (optax.apply_updates(layers, updates), state), None

    (layers, _), _ = jax.lax.scan(epoch, (layers, opt.init(layers)), None, length=config.epochs)
    return NetQ(layers, x_mean, x_std, y_mean, y_std)


def fit_tree(config: QConfig, seed: int, x: npt.ArrayLike, y: npt.ArrayLike, valid: npt.ArrayLike) -> QModel:
    """Fit the CE-Tree ensemble (scikit-learn ``ExtraTreesRegressor``) on the valid rows (host)."""
    from sklearn.ensemble import ExtraTreesRegressor

    valid = np.asarray(valid, bool)
    model = ExtraTreesRegressor(
        n_estimators=config.n_trees,
        max_features=None,  # K = number of inputs (thesis §4.5)
        min_samples_split=config.min_samples_split,
        random_state=int(seed),
        n_jobs=1,
    )
    return model.fit(np.asarray(x)[valid], np.asarray(y)[valid])


def q_value(config: QConfig, params: QParams, model: QModel, s: ArrayLike, a: ArrayLike) -> jax.Array | np.ndarray:
    """Q(s, a) of a fitted model: s (K, ds), a (K, da) -> (K,). Numpy for trees, JAX otherwise."""
    if config.regressor == "tree":
        return model.predict(np.concatenate([np.asarray(s), np.asarray(a)], axis=1).astype(np.float32))
    x = jnp.concatenate([s, a], axis=1)
    if config.regressor == "lwr":
        metric = jnp.concatenate([params.state_metric, params.action_metric]).astype(x.dtype)
        lp = lwr.Params(metric=metric, ridge=params.ridge.astype(x.dtype))
        return lwr.predict(config.lwr_config, lp, model.x, model.y, x, weights=model.weight)  # thesis Eq. 4.15
    return _mlp(model.layers, (x - model.x_mean[None, :]) / model.x_std[None, :]) * model.y_std + model.y_mean


def fit_q(key: Key, config: QConfig, params: QParams, x: jax.Array, y: jax.Array, valid: jax.Array) -> QModel:
    """Regress Q on (x (N, ds+da), y (N,)) over the ``valid`` (N,) rows (thesis Eq. 4.2)."""
    if config.regressor == "tree":
        seed = int(np.asarray(jax.random.randint(key, (), 0, 2**31 - 1)))
        return fit_tree(config, seed, x, y, valid)
    if config.regressor == "lwr":
        return LWRQ(x=x, y=jnp.where(valid, y, 0.0), weight=valid.astype(x.dtype))
    return fit_net(key, config, params, x, y, valid)


# ---------------------------------------------------------------------------------------------
# CE-FQI: one FQI run and the CE-greedy policy


@config_dataclass
class Config:
    """Static settings of a CE-FQI learner.

    Attributes:
      q: the Q regressor (:class:`QConfig`).
      ce: the CE max (:class:`CEConfig`).
      n_iterations: L, FQI iterations per run.
    """

    q: QConfig
    ce: CEConfig
    n_iterations: int

    def __post_init__(self) -> None:
        check_int("n_iterations", self.n_iterations, 1)
        if self.q.action_dim != self.ce.action_dim:
            raise ValueError(f"q.action_dim={self.q.action_dim} and ce.action_dim={self.ce.action_dim} differ")


@pytree_dataclass
class Params:
    """Sweepable numbers of a CE-FQI learner.

    Attributes:
      q: :class:`QParams`.
      gamma: () discount γ (thesis Ch. 4: 0.99).
      action_low: (da,) lower action bounds.
      action_high: (da,) upper action bounds.
      noise_std: () exploration noise ε ~ N(0, noise_std²) (thesis §4.5: N(0, 1.0)).
    """

    q: QParams
    gamma: jax.Array
    action_low: jax.Array
    action_high: jax.Array
    noise_std: jax.Array


def make_config(regressor: str, state_dim: int, action_dim: int, n_iterations: int, **q_overrides: Any) -> Config:
    """A :class:`Config` with the thesis' CE settings for ``action_dim``."""
    return Config(QConfig(regressor, state_dim, action_dim, **q_overrides), CEConfig(action_dim), n_iterations)


def default_params(
    config: Config,
    action_low: ArrayLike,
    action_high: ArrayLike,
    *,
    state_metric: ArrayLike | None = None,
    action_metric: ArrayLike | None = None,
    ridge: float = 1e-4,
    gamma: float = 0.99,
    noise_std: float = 1.0,
    dtype: DTypeLike = jnp.float32,
) -> Params:
    """Params with γ = 0.99 and ε ~ N(0, 1) (thesis §4.5); LWR metrics as LAWER's."""
    low, high = jnp.asarray(action_low, dtype), jnp.asarray(action_high, dtype)
    da = config.q.action_dim
    if low.shape != (da,) or high.shape != (da,) or not bool(jnp.all(high > low)):
        raise ValueError(f"action_low / action_high must have shape ({da},) with high > low; got {low} / {high}")
    check_interval("gamma", gamma, 0.0, 1.0)
    check_nonnegative("noise_std", noise_std)
    q = default_q_params(config.q, state_metric, action_metric, ridge, dtype)
    return Params(q, jnp.asarray(gamma, dtype), low, high, jnp.asarray(noise_std, dtype))


def greedy_value(
    key: Key, config: Config, params: Params, model: QModel, s: jax.Array | np.ndarray
) -> tuple[jax.Array, jax.Array] | tuple[np.ndarray, np.ndarray]:
    """max_a' Q(s, a') of a fitted model at s (M, ds) by the CE max -> ((M, da), (M,))."""
    q_fn = partial(q_value, config.q, params.q, model)
    if config.q.host:
        rng = np.random.default_rng(np.asarray(jax.random.key_data(key)).ravel())
        return ce_max_host(rng, q_fn, s, params.action_low, params.action_high, config.ce)
    return ce_max(key, q_fn, s, params.action_low, params.action_high, config.ce)


def act(key: Key, config: Config, params: Params, model: QModel, s: jax.Array, explore: ArrayLike) -> jax.Array:
    """The CE-greedy action at one state s (ds,) plus ε ~ N(0, noise_std²) when ``explore`` (thesis §4.5).

    JAX regressors only (jittable; ``explore`` a () bool). Returns (da,) clipped to the bounds.
    """
    k_ce, k_noise = jax.random.split(key)
    a, _ = greedy_value(k_ce, config, params, model, s[None, :])
    noise = params.noise_std * jax.random.normal(k_noise, a[0].shape, a.dtype)
    return jnp.clip(a[0] + jnp.where(explore, noise, 0.0), params.action_low, params.action_high)


def act_host(
    config: Config, params: Params, model: QModel, s: npt.ArrayLike, rng: np.random.Generator, explore: npt.ArrayLike
) -> np.ndarray:
    """:func:`act` for a batch of states s (B, ds) on the host (CE-Tree) -> (B, da); ``explore`` bool or (B,)."""
    s = np.asarray(s, np.float32)
    low, high = np.asarray(params.action_low), np.asarray(params.action_high)
    q_fn = partial(q_value, config.q, params.q, model)
    a, _ = ce_max_host(rng, q_fn, s, low, high, config.ce)
    explore_rows = np.broadcast_to(np.asarray(explore, bool), (s.shape[0],))
    a = a + np.where(explore_rows[:, None], float(params.noise_std) * rng.standard_normal(a.shape), 0.0)
    return np.clip(a, low, high).astype(np.float32)


def fit(key: Key, config: Config, params: Params, transitions: fqi.Transitions) -> fqi.FQIResult:
    """One CE-FQI run from Q_0 = 0 on ``transitions`` (an :class:`mpjax.value.fqi.Transitions`).

    JAX regressors run as one ``lax.scan`` (jittable); the tree regressor as a host loop.

    Returns:
      :class:`mpjax.value.fqi.FQIResult`; its ``model`` is the final Q model (a :class:`LWRQ`,
      :class:`NetQ` or scikit-learn ensemble).
    """
    k_fit, k_ce = jax.random.split(key)
    factors = fqi.discount_factors(transitions, gamma=params.gamma)

    def fit_fn(x, y, valid):
        return fit_q(k_fit, config.q, params.q, x, y, valid)

    def greedy_fn(model, s_next):
        return greedy_value(k_ce, config, params, model, s_next)[1]

    return fqi.fitted_q_iteration(fit_fn, greedy_fn, transitions, config.n_iterations, factors, host=config.q.host)
