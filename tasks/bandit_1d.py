"""Task ``bandit-1d``: the 1-D continuum-armed-bandit benchmark of Kroemer et al. (2010), Sec. 4.1.

"The policies were tested on the same set of 100 randomly generated 7th order spline reward
functions. The rewards were superimposed with uniform noise of width 0.1, but restricted to a
range of [0, 1]. The space of bandits was also restricted to a range between 0 and 1."

Notation:
  x ∈ [0, 1]            the arm (action)
  p, K                  spline degree and number of B-spline coefficients
  t_0 ≤ … ≤ t_{K+p}     the clamped, uniform knot vector: p + 1 zeros, K − p − 1 equispaced
                        interior knots, p + 1 ones
  B_{j,p}(x)            the B-spline basis (Cox–de Boor recursion, de Boor 1978 Ch. IX):
                        B_{j,0} = [t_j ≤ x < t_{j+1}],
                        B_{j,d} = (x − t_j)/(t_{j+d} − t_j) B_{j,d−1}
                                + (t_{j+d+1} − x)/(t_{j+d+1} − t_{j+1}) B_{j+1,d−1}
  s(x) = Σ_j c_j B_{j,p}(x)                      the raw spline, c_j ~ U[0, 1]
  f(x) = clip((s(x) − s_min) / (s_max − s_min), 0, 1)   the reward function, min 0, max 1
  r = clip(f(x) + ε, 0, 1),  ε ~ U(−w/2, w/2),  w = 0.1  an observed reward
  f̄(x) = E[r | x]                                the expected reward (closed form below)

Expected reward of a clipped uniform perturbation (h = w/2; exact for f ∈ [0, 1], w ≤ 2):

  f̄ = f − max(0, f + h − 1)² / (4h) + max(0, h − f)² / (4h)                     (B1)

so the best possible expected reward is f̄(1) = 1 − w/8 = 0.9875, the paper's "maximum expected
reward given the noise" (Fig. 8's dashed line).

**Chosen** (the paper gives only "7th order spline"):

* degree p = 7 (``Bandit1DConfig.degree``) with K = 12 coefficients (4 interior knots); the
  coefficients are i.i.d. U[0, 1] — a random smooth function, not an interpolant (an interpolating
  degree-7 spline through random values overshoots wildly between knots). Such functions have
  on average 3.3 local maxima on [0, 1], their mean value is 0.50 (random play earns ≈ 0.5, the
  level of the paper's CAB1), and about a quarter have a second peak above 0.9 (the paper: "in
  several trials, the reward function had two distinct peaks with near-optimal rewards").
* Each function is normalised affinely to min 0 and max 1, the extremes taken on a uniform grid
  of ``n_grid`` = 4097 points; f is clipped to [0, 1] so that the range holds exactly (the
  grid's error on a degree-7 spline is far below float32 resolution of the reward).
* Function i of ``sample_functions(key, n)`` is drawn from ``jax.random.split(key, n)[i]`` alone,
  so a set is reproducible from the key and its first m functions do not depend on n.
* The "expected reward" of an action is (B1), the paper's Fig. 8 quantity; ``reward`` is the
  noise-free f.

**Chosen — fitting the task protocol.** A bandit is a reward-function family, not a dynamical
system. The registered task ``bandit-1d`` is the one-decision episode of one member: no state
(S = 0) and no context (C = 0), action (1,) in [0, 1], horizon 1; ``step`` returns an observed
reward r and terminates. Its ``params`` carry the function, so ``vmap`` over ``params.function``
runs a set of functions (what the benchmark does); config fields ``seed``, ``n_functions`` and
``function_index`` pick the default member: function ``function_index`` of
``sample_functions(PRNGKey(seed), n_functions)``. The module-level functions
(:func:`sample_functions`, :func:`reward`, :func:`expected_reward`, :func:`observe`) are what
the learners and the ``cgb-bandit`` reproduction use.

References: O. Kroemer, R. Detry, J. Piater, J. Peters (2010). Combining active learning and
reactive control for robot grasping. Robotics and Autonomous Systems 58(9), Sec. 4.1.
C. de Boor (1978). A Practical Guide to Splines, Ch. IX (the B-spline recursion).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from mpjax._struct import config_dataclass, pytree_dataclass, static_field
from mpjax.task import AnalyticTask, TaskConfig, TaskEntry
from mpjax.types import Key

NOISE_WIDTH = 0.1  # Sec. 4.1: "uniform noise of width 0.1"
N_FUNCTIONS = 100  # Sec. 4.1: "the same set of 100 randomly generated ... functions"


def _check_int(name: str, value, minimum: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < minimum:
        raise ValueError(f"{name}={value!r} must be an integer >= {minimum}")


@config_dataclass
class Bandit1DConfig(TaskConfig):
    """Static description of the spline family and of the registered one-pull episode.

    Attributes:
      horizon: 1 (one pull per episode).
      dt: unused by the bandit (1.0).
      degree: spline degree p (>= 1); 7.
      n_coefficients: K (>= degree + 1); 12.
      n_grid: grid size for the min/max normalisation (>= 2).
      seed, n_functions, function_index: the default member of the registered task is function
        ``function_index`` (0 <= index < n_functions) of ``sample_functions(PRNGKey(seed), n_functions)``.
    """

    horizon: int = 1
    dt: float = 1.0
    degree: int = 7
    n_coefficients: int = 12
    n_grid: int = 4097
    seed: int = 0
    n_functions: int = N_FUNCTIONS
    function_index: int = 0

    def validate(self) -> None:
        super().validate()
        if self.horizon != 1:
            raise ValueError(f"horizon={self.horizon!r}: the bandit episode is one pull; allowed: 1")
        _check_int("degree", self.degree, 1)
        _check_int("n_coefficients", self.n_coefficients, self.degree + 1)
        _check_int("n_grid", self.n_grid, 2)
        _check_int("seed", self.seed, 0)
        _check_int("n_functions", self.n_functions, 1)
        _check_int("function_index", self.function_index, 0)
        if self.function_index >= self.n_functions:
            raise ValueError(f"function_index={self.function_index!r} must be < n_functions={self.n_functions}")

    def knots(self) -> np.ndarray:
        """(K + p + 1,) the clamped uniform knot vector on [0, 1]."""
        p, k = self.degree, self.n_coefficients
        inner = np.linspace(0.0, 1.0, k - p + 1)[1:-1]
        return np.concatenate([np.zeros(p + 1), inner, np.ones(p + 1)])


def default_config(**overrides) -> Bandit1DConfig:
    """The benchmark's constants (degree 7, 12 coefficients), changed by ``overrides``."""
    config = Bandit1DConfig(**overrides)
    config.validate()
    return config


@pytree_dataclass
class RewardFunction:
    """One member of the family (a leading batch axis when drawn by :func:`sample_functions`).

    Attributes:
      coef: (K,) B-spline coefficients c_j.
      offset: () s_min, the grid minimum of the raw spline.
      scale: () s_max − s_min (> 0).
    """

    coef: jax.Array
    offset: jax.Array
    scale: jax.Array


def basis(config: Bandit1DConfig, x) -> jax.Array:
    """B-spline basis B_{j,p}(x) (Cox–de Boor).

    Args:
      config: the family's config.
      x: (...,) points; clipped to [0, 1].

    Returns:
      (..., K) basis values (each row sums to 1).
    """
    t = config.knots()
    p, k = config.degree, config.n_coefficients
    x = jnp.clip(jnp.asarray(x), 0.0, 1.0)[..., None]
    lead = (1,) * (x.ndim - 1)

    def row(a):  # a knot-indexed constant, broadcast explicitly against x (..., 1)
        return jnp.asarray(a, x.dtype).reshape(lead + a.shape)

    lo, hi = t[:-1], t[1:]
    b = ((x >= row(lo)) & (x < row(hi))).astype(x.dtype)  # B_{j,0}, j = 0 … K + p − 1
    # x = 1 belongs to the last non-empty interval [t_{K−1}, t_K]
    last = np.zeros(len(lo), bool)
    last[k - 1] = True
    b = jnp.where(jnp.asarray(last).reshape(lead + last.shape) & (x >= 1.0), 1.0, b).astype(x.dtype)
    for d in range(1, p + 1):
        n = len(t) - 1 - d
        den1, den2 = t[d : d + n] - t[:n], t[d + 1 : d + 1 + n] - t[1 : 1 + n]
        inv1 = np.where(den1 > 0, 1.0 / np.where(den1 > 0, den1, 1.0), 0.0)
        inv2 = np.where(den2 > 0, 1.0 / np.where(den2 > 0, den2, 1.0), 0.0)
        left = (x - row(t[:n])) * row(inv1)
        right = (row(t[d + 1 : d + 1 + n]) - x) * row(inv2)
        b = left * b[..., :n] + right * b[..., 1 : n + 1]  # Cox–de Boor
    return b


def _raw(config: Bandit1DConfig, coef, x) -> jax.Array:
    return basis(config, x) @ coef


def _check_functions(config: Bandit1DConfig, fn: RewardFunction) -> None:
    if not isinstance(fn, RewardFunction):
        raise ValueError(f"fn must be a RewardFunction; got {type(fn).__name__}")
    if jnp.shape(fn.coef)[-1:] != (config.n_coefficients,):
        raise ValueError(f"fn.coef must have shape (..., {config.n_coefficients}); got {jnp.shape(fn.coef)}")


def _check_x(x) -> jax.Array:
    x = jnp.asarray(x)
    if not jnp.issubdtype(x.dtype, jnp.floating):
        raise ValueError(f"x must be floating point; got {x.dtype}")
    return x


def _check_width(noise_width) -> None:
    try:
        w = float(noise_width)
    except (TypeError, jax.errors.ConcretizationTypeError):
        return  # traced: checked where it was made
    if not 0.0 <= w <= 2.0:
        raise ValueError(f"noise_width={w!r} must be in [0, 2]")


def sample_function(key: Key, config: Bandit1DConfig, dtype=None) -> RewardFunction:
    """Draw one reward function: coefficients ~ U[0, 1], normalised to min 0, max 1 on the grid."""
    dtype = dtype or config.jnp_dtype
    coef = jax.random.uniform(key, (config.n_coefficients,), dtype)
    s = _raw(config, coef, jnp.linspace(0.0, 1.0, config.n_grid, dtype=dtype))
    lo, hi = jnp.min(s), jnp.max(s)
    return RewardFunction(coef=coef, offset=lo, scale=jnp.maximum(hi - lo, jnp.finfo(dtype).tiny))


def sample_functions(key: Key, n: int, config: Bandit1DConfig | None = None, dtype=None) -> RewardFunction:
    """Draw the benchmark's set of ``n`` reward functions.

    Args:
      key: PRNG key; function i depends only on ``jax.random.split(key, n)[i]``.
      n: number of functions (>= 1); the paper's 100.
      config: the family (default :func:`default_config`).
      dtype: float dtype (default the config's).

    Returns:
      A :class:`RewardFunction` with leaves of shape (n, K) and (n,).
    """
    _check_int("n", n, 1)
    config = config or default_config()
    return _sample_all(key, n, config, jnp.dtype(dtype or config.jnp_dtype))


_sample_one = jax.jit(sample_function, static_argnums=(1, 2))


@functools.partial(jax.jit, static_argnums=(1, 2, 3))
def _sample_all(key: Key, n: int, config: Bandit1DConfig, dtype) -> RewardFunction:
    return jax.vmap(lambda k: sample_function(k, config, dtype))(jax.random.split(key, n))


def reward(config: Bandit1DConfig, fn: RewardFunction, x) -> jax.Array:
    """The noise-free reward f(x) ∈ [0, 1] of one function.

    Args:
      config: the family.
      fn: one :class:`RewardFunction` (coef (K,)).
      x: (...,) arms in [0, 1] (clipped).

    Returns:
      (...,) f(x).
    """
    _check_functions(config, fn)
    x = _check_x(x)
    return jnp.clip((_raw(config, fn.coef, x) - fn.offset) / fn.scale, 0.0, 1.0)


def clipped_mean(f, noise_width=NOISE_WIDTH) -> jax.Array:
    """E[clip(f + ε, 0, 1)], ε ~ U(−w/2, w/2), for f ∈ [0, 1] (Eq. B1); shape of ``f``."""
    _check_width(noise_width)
    h = jnp.asarray(noise_width, jnp.asarray(f).dtype) / 2
    safe = jnp.maximum(h, jnp.finfo(h.dtype).tiny)
    over, under = jnp.maximum(0.0, f + h - 1.0), jnp.maximum(0.0, h - f)
    return jnp.where(h > 0, f - over**2 / (4 * safe) + under**2 / (4 * safe), f)  # Eq. B1


def expected_reward(config: Bandit1DConfig, fn: RewardFunction, x, noise_width=NOISE_WIDTH) -> jax.Array:
    """f̄(x) = E[observed reward | x] (Eq. B1): the quantity the paper's Fig. 8 and Table 1 average.

    Args: as :func:`reward`, plus ``noise_width`` w ∈ [0, 2].

    Returns:
      (...,) f̄(x).
    """
    return clipped_mean(reward(config, fn, x), noise_width)


def max_expected_reward(noise_width=NOISE_WIDTH) -> float:
    """f̄ at f = 1: 1 − w/8 (0.9875 for w = 0.1), the dashed line of Fig. 8."""
    _check_width(noise_width)
    return 1.0 - float(noise_width) / 8.0


def observe(key: Key, config: Bandit1DConfig, fn: RewardFunction, x, noise_width=NOISE_WIDTH) -> jax.Array:
    """A noisy pull: clip(f(x) + ε, 0, 1), ε ~ U(−w/2, w/2) i.i.d. per element of x.

    Args:
      key: PRNG key of the noise.
      config, fn, x: as :func:`reward`.
      noise_width: w ∈ [0, 2].

    Returns:
      (...,) observed rewards in [0, 1].
    """
    _check_width(noise_width)
    f = reward(config, fn, x)
    h = jnp.asarray(noise_width, f.dtype) / 2
    eps = jax.random.uniform(key, f.shape, f.dtype, -1.0, 1.0) * h
    return jnp.clip(f + eps, 0.0, 1.0)


def optimum(config: Bandit1DConfig, fn: RewardFunction) -> tuple[jax.Array, jax.Array]:
    """``(x*, f(x*))`` of one function on the normalisation grid (f(x*) = 1 up to rounding)."""
    _check_functions(config, fn)
    grid = jnp.linspace(0.0, 1.0, config.n_grid, dtype=fn.coef.dtype)
    f = reward(config, fn, grid)
    i = jnp.argmax(f)
    return grid[i], f[i]


# ---------------------------------------------------------------------------------------
# The registered one-pull task


@pytree_dataclass
class Bandit1DParams:
    """Params of the registered task: one reward function, the noise width and the arm bounds (1,)."""

    function: RewardFunction
    noise_width: jax.Array
    action_low: jax.Array
    action_high: jax.Array


def default_params(config: Bandit1DConfig) -> Bandit1DParams:
    dtype = config.jnp_dtype
    # function ``function_index`` of sample_functions(PRNGKey(seed), n_functions), drawn alone
    key = jax.random.split(jax.random.PRNGKey(config.seed), config.n_functions)[config.function_index]
    fn = _sample_one(key, config, jnp.dtype(dtype))
    return Bandit1DParams(
        function=fn,
        noise_width=jnp.asarray(NOISE_WIDTH, dtype),
        action_low=jnp.zeros((1,), dtype),
        action_high=jnp.ones((1,), dtype),
    )


@pytree_dataclass
class Bandit1D(AnalyticTask):
    """One pull of one spline bandit: S = 0, C = 0, A = 1, horizon 1; reward = a noisy pull."""

    name = "bandit-1d"
    state_dim = 0
    action_dim = 1
    context_dim = 0
    config: Bandit1DConfig = static_field()
    params: Bandit1DParams

    def initial(self, key):
        return jnp.zeros((0,), self.dtype), jnp.zeros((0,), self.dtype)

    def transition(self, key, state, u):
        p = self.params
        r = observe(key, self.config, p.function, u[0], p.noise_width)
        return jnp.zeros((0,), self.dtype), r, jnp.ones((), bool)

    def expected_reward(self, action) -> jax.Array:
        """f̄ () of an action (1,)."""
        return expected_reward(self.config, self.params.function, action[0], self.params.noise_width)

    def validate_params(self) -> None:
        _check_width(self.params.noise_width)
        lo, hi = np.asarray(self.params.action_low), np.asarray(self.params.action_high)
        if lo[0] < 0.0 or hi[0] > 1.0:
            raise ValueError(f"action bounds [{lo[0]}, {hi[0]}] must lie within [0, 1]")


ENTRY = TaskEntry(
    name=Bandit1D.name,
    task_cls=Bandit1D,
    config_cls=Bandit1DConfig,
    default_params=default_params,
    description="1-D continuum-armed bandit, random degree-7 spline rewards + U(±0.05) noise (Kroemer 2010 §4.1)",
)
