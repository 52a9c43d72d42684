"""AICO: approximate inference control for constrained systems (thesis Ch. 8, Algorithm 2).

AICO (Toussaint 2009) treats optimal control as inference: a binary "reward event" z_t with
P(z_t = 1 | x_t, u_t) ∝ exp(−½ c_t(x_t, u_t)) is observed at every step, and the posterior
over trajectories given z_{0:T} = 1 is computed by Gaussian message passing on a linearised
model, re-linearised at the new trajectory until the cost converges — an extended Kalman
smoother. The thesis' variant (Ch. 8 appendix "Approximate Inference Control") adds torque
and joint limits and damps the feedback controller instead of the beliefs.

Notation (one problem; n state, m control dimensions, T transitions, steps t = 0 … T):

  x_{t+1} = F(x_t, u_t) + ε_t,  ε_t ~ N(0, Q)        discrete dynamics, planning noise Q = diag(q)
  F ≈ A_t x + a_t + B_t u around (x̂_t, û_t)          Eq. 8.12 (autodiff Jacobians of F)
  c_t(x, u) ≈ xᵀR_t x − 2 r_tᵀx + uᵀH_t u − 2 h_tᵀu   second-order expansion at (x̂_t, û_t)
  φ_t(x) = N[x | r_t, R_t],  P(u_t) = N[u | h_t, Ĥ_t]  Eqs. 8.13, 8.14, 8.17 (canonical form N[x|a, A])
  Ĥ_t = H_t + H^U_t + H^L_t,  h_t += H^U_t u_max + H^L_t u_min   torque limits (Eq. 8.17): H^U_t[i] = w_u
                                                    where û_t[i] > u_max[i], else 0 (H^L alike)
  R_t += H^Q_t,  r_t += H^Q_t x_lim                  joint limits, "implemented similarly"
  Q̄_t = Q + B Ĥ⁻¹ Bᵀ,  â_t = a_t + B Ĥ⁻¹ h_t          Eq. 8.18 (controls integrated out)
  α_t = N[x | s_t, S_t],  β_t = N[x | v_t, V_t],  bars: S̄ = S + R, s̄ = s + r, V̄ = V + R, v̄ = v + r

  forward (8.19–8.21, corrected):  S_{t+1} = (A S̄_t⁻¹ Aᵀ + Q̄)⁻¹,  s_{t+1} = S_{t+1} (A S̄_t⁻¹ s̄_t + â_t)
  backward (8.22–8.24):  V_t = Aᵀ (Q̄ + V̄_{t+1}⁻¹)⁻¹ A,  v_t = Aᵀ (Q̄ + V̄_{t+1}⁻¹)⁻¹ (V̄_{t+1}⁻¹ v̄_{t+1} − â_t)
  controller (8.25–8.26):  V* = (Q + V̄_{t+1}⁻¹)⁻¹,  M_t = Bᵀ V* B + Ĥ_t,
      o_t = M_t⁻¹ (Bᵀ V* V̄_{t+1}⁻¹ v̄_{t+1} − Bᵀ V* a_t + h_t),   O_t = −M_t⁻¹ Bᵀ V* A_t,   u_t = o_t + O_t x_t

The spec's corrections are used (spec §8.3, §5 items 9–10): the forward term is Aᵀ Q̄⁻¹ A (the
extracted A⁻ᵀ Q̄⁻¹ A⁻¹ is not the Gaussian propagation), B Ĥ⁻¹ h is counted once (in â), and
the controller mean uses a_t, not â_t. All inverses of V̄ are avoided with the identities
(Q + V̄⁻¹)⁻¹ = (I + V̄ Q)⁻¹ V̄ and (Q + V̄⁻¹)⁻¹ V̄⁻¹ = (I + V̄ Q)⁻¹, so V̄ may be singular (V_T = 0
and a cost that ignores some state dimensions).

Algorithm 2 (one iteration k): linearise the dynamics and expand the cost along the current
trajectory; backward messages and the controller (o_t, O_t); damp the controller,
ô ← (1 − η) ô + η o, Ô ← (1 − η) Ô + η O (η = ``damping``; at k = 0, ô = o — the literal
algorithm blends from zero, a typo, spec §5 item 14); roll the controller out on the
*linearised* model from x₀ to get the next linearisation point; stop when the intrinsic cost
L = Σ_t c_t changes by less than ``tolerance``·|L| or after ``max_iterations``.

With Q = 0 and a linear-quadratic problem, the backward message V̄_t is the Riccati matrix of
the finite-horizon LQR and the controller is the LQR controller (the Gaussian integral over u
equals exp(−min_u ...) up to a constant), which the tests check to 1e-9. With Q > 0 the
planner is risk-seeking (V* < V̄), which the thesis leaves open; Q = 0 is the default.

**Chosen** where the texts are silent (spec §5 item 14): η = 1 (no damping) by default; the
tolerance 1e-4 relative; at most 50 iterations; Q = 0; V_T = 0, v_T = 0; S₀ = 10¹⁰ I (Algorithm
2); the limit weights w_u, w_x are arguments (:class:`Limits`); the cost's x–u cross terms are
dropped (AICO's control prior is state-independent); the forward messages do not enter the
controller in Algorithm 2 (the next linearisation point is the controller's rollout), so they
are computed only with ``Config.belief`` (belief means and covariances of the last iteration).
``rollout="nonlinear"`` rolls the controller out on F itself (iLQR-style), not in the thesis.
A non-finite iteration (the linearised rollout of an aggressive controller can overflow) is
rejected: the previous iterate is kept, η is halved for the following iterations, and after
ten rejections the solve stops (``nonfinite`` flags that any iteration was rejected;
not in the thesis, whose η is fixed).

Parallel in time (``Config.sweep``). The backward messages are a backward information filter,
so they are the suffix combinations of per-step elements e_t = (Ã_t, b̃_t, C_t, η_t, J_t) under
an associative operator (Särkkä & García-Fernández 2021; the same operator as their parallel
Kalman filter, read backwards, and as the parallel LQT of Särkkä & García-Fernández 2023):
e_t holds the conditional x_{t+1} | x_t, φ_{t+1} ~ N(Ã_t x_t + b̃_t, C_t) and the information
N[x_t | η_t, J_t] that φ_{t+1} carries about x_t; the elements come from the sequential step
applied to the zero message, ``jax.lax.associative_scan`` combines them in O(log T) depth, and
the controller follows at every t at once. The linearised rollout is the prefix composition of
the closed-loop affine maps x ↦ (A_t + B_t O_t) x + a_t + B_t o_t. Both equal the sequential
recursions to ~1e-10 relative in float64 (tested on the LQG and 4-link problems); they do ~2–3×
the arithmetic, so the CPU default stays sequential. The nonlinear rollout is sequential by
nature. All forms avoid Ĥ⁻¹ (W â = W a + V*B M⁻¹ h), which matters for cheap control
(the 4-link benchmark's Ĥ = 10⁻⁵ I).

Not in the thesis, **chosen**: ``rollout="nonlinear"`` uses iLQR's backtracking line search —
u_t = û_t + η k_t + O_t (x_t − x̂_t) with k_t = o_t + O_t x̂_t − û_t, η halved (up to 30 times)
until the cost does not rise beyond ``tolerance``·|L| — where the plain blend diverged on a
cart-pole swing-up (costs ~1e57 at η = 1, 0.5, 0.2); a step that cannot lower the cost stops
the solve (``Plan.stalled``). The linearised rollout keeps Algorithm 2's fixed η. Every plan
also reports its controller executed on F itself (``Plan.executed_*``): ``states``/``cost`` are
of the model AICO rolled out on. Problems of a batch run in lock-step or one after another
(:func:`map_problems`); the backward pass has a square-root form for float32 (``Config.factor``).

References: M. Toussaint (2009), Robot trajectory optimization using approximate inference,
ICML; G. Neumann (2012), thesis Ch. 8 and its appendix "Approximate Inference Control"
(Algorithm 2); S. Särkkä and Á. F. García-Fernández (2021), Temporal parallelization of
Bayesian smoothers, IEEE TAC 66(1); S. Särkkä and Á. F. García-Fernández (2023), Temporal
parallelization of dynamic programming and linear quadratic control, IEEE TAC 68(2).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import numpy.typing as npt
from jax.typing import DTypeLike

from mpjax import sharding
from mpjax._checks import check_finite, check_float, host_real_array, real_array, real_scalar_or_array
from mpjax._struct import config_dataclass, pytree_dataclass
from mpjax.planning._sqrt_riccati import backward_sqrt
from mpjax.types import Key

ROLLOUTS = ("linearized", "nonlinear")
SWEEPS = ("auto", "sequential", "parallel")
LOOPS = ("while", "scan")
BATCHINGS = ("auto", "vmap", "map")
FACTORS = ("auto", "ordinary", "square-root")
_LINE_SEARCH_STEPS = 30  # nonlinear rollout: η, η/2, …, η/2²⁹

Dynamics = Callable[[jax.Array, jax.Array], jax.Array]
Cost = Callable[[jax.Array, jax.Array, jax.Array], jax.Array]


@config_dataclass
class Config:
    """Static settings of :func:`solve`.

    Attributes:
      max_iterations: cap on AICO iterations k (≥ 1).
      rollout: ``"linearized"`` (Algorithm 2) or ``"nonlinear"`` (the next linearisation point
        is the controller rolled out on the dynamics F itself).
      belief: also compute the forward messages and return the belief of the last iteration.
      sweep: how the backward messages and the linearised rollout run over time:
        ``"sequential"`` (one ``lax.scan`` step per time step, T steps deep: the reference),
        ``"parallel"`` (``lax.associative_scan``, O(log T) deep and ~2–3× the arithmetic), or
        ``"auto"``: parallel in float64 where JAX's default backend is not the CPU (a GPU runs
        a sequential step at kernel-launch latency; a CPU core runs it at full speed), see
        :meth:`parallel_in_time`.
      loop: ``"while"`` (``lax.while_loop`` until converged: under ``vmap`` until the last
        problem converges) or ``"scan"`` (always ``max_iterations`` iterations, a converged
        problem masked: same results, no data-dependent trip count).
      factor: the sequential backward pass in ``"ordinary"`` form (the information matrices
        themselves) or ``"square-root"`` form (:mod:`mpjax.planning._sqrt_riccati`: QR updates of
        their factors, which keeps about half the exponent of their condition numbers — the
        4-link balancer's reach 10⁷, past float32's 1/ε); ``"auto"``: square-root in float32,
        ordinary in float64. The parallel sweep has the ordinary form only.
    """

    max_iterations: int = 50
    rollout: str = "linearized"
    belief: bool = False
    sweep: str = "auto"
    loop: str = "while"
    factor: str = "auto"

    def __post_init__(self) -> None:
        it = self.max_iterations
        if isinstance(it, bool) or not isinstance(it, int | np.integer) or it < 1:
            raise ValueError(f"aico.Config.max_iterations={it!r} must be an integer ≥ 1")
        if self.rollout not in ROLLOUTS:
            raise ValueError(f"aico.Config.rollout={self.rollout!r} is not known; allowed: {', '.join(ROLLOUTS)}")
        if not isinstance(self.belief, bool | np.bool_):
            raise ValueError(f"aico.Config.belief={self.belief!r} must be True or False")
        if self.sweep not in SWEEPS:
            raise ValueError(f"aico.Config.sweep={self.sweep!r} is not known; allowed: {', '.join(SWEEPS)}")
        if self.loop not in LOOPS:
            raise ValueError(f"aico.Config.loop={self.loop!r} is not known; allowed: {', '.join(LOOPS)}")
        if self.factor not in FACTORS:
            raise ValueError(f"aico.Config.factor={self.factor!r} is not known; allowed: {', '.join(FACTORS)}")
        if self.factor == "square-root" and self.sweep == "parallel":
            raise ValueError('aico.Config.factor="square-root" has no parallel sweep; use sweep="sequential" or "auto"')

    def parallel_in_time(self, dtype: DTypeLike = jnp.float64) -> bool:
        """Whether :func:`solve` runs the parallel-in-time sweeps for states of ``dtype``.

        ``sweep="auto"`` (resolved at trace time): parallel where JAX's default backend is not
        the CPU and the dtype is float64; float32 runs the sequential square-root form (the
        parallel sweep has the ordinary form only, which float32 cannot hold on ill-conditioned
        problems such as the 4-link balancer).
        """
        if self.sweep == "auto":
            return jax.default_backend() != "cpu" and jnp.dtype(dtype) == jnp.float64
        return self.sweep == "parallel"

    def square_root(self, dtype: DTypeLike) -> bool:
        """Whether the backward pass runs in square-root form for states of ``dtype``."""
        if self.parallel_in_time(dtype):
            return False
        if self.factor == "auto":
            return jnp.dtype(dtype) == jnp.float32
        return self.factor == "square-root"


@pytree_dataclass
class Params:
    """Sweepable settings (scalars () unless noted).

    Attributes:
      damping: η ∈ (0, 1], the controller's learning rate (1 = no damping).
      tolerance: relative change of the intrinsic cost that counts as converged.
      planning_noise: (n,) diagonal of the planning noise covariance Q (≥ 0).
      initial_precision: S₀ = initial_precision · I, the forward message of the known x₀.
    """

    damping: jax.Array
    tolerance: jax.Array
    planning_noise: jax.Array
    initial_precision: jax.Array


def default_params(
    n_state: int,
    *,
    damping: float = 1.0,
    tolerance: float = 1e-4,
    planning_noise: npt.ArrayLike = 0.0,
    dtype: DTypeLike | None = None,
) -> Params:
    """Params with the defaults of the module docstring; ``planning_noise`` scalar or (n,).

    dtype: float dtype of every field; default: JAX's default float, float64 under
    ``jax_enable_x64`` (resolved at call time).
    """
    check_float("damping", damping, 0.0, 1.0)
    check_float("tolerance", tolerance, 0.0, low_open=False)
    q = host_real_array("planning_noise", planning_noise)
    if q.shape not in ((), (n_state,)):
        raise ValueError(f"planning_noise has shape {q.shape}; allowed: () or ({n_state},)")
    q = np.broadcast_to(q, (n_state,))
    if not np.all(np.isfinite(q) & (q >= 0)):
        raise ValueError(f"planning_noise={planning_noise!r} must be finite and ≥ 0")
    dtype = jnp.result_type(float) if dtype is None else dtype
    return Params(
        damping=real_scalar_or_array("damping", damping, dtype),
        tolerance=real_scalar_or_array("tolerance", tolerance, dtype),
        planning_noise=real_scalar_or_array("planning_noise", q, dtype),
        initial_precision=jnp.asarray(1e10, dtype),
    )


@pytree_dataclass
class Limits:
    """Box limits handled by switched quadratic penalties (thesis Eq. 8.17 and c^q_t).

    Attributes:
      u_low, u_high: (m,) torque limits (±inf for none).
      u_weight: () w_u, the non-zero entry of H^U_t / H^L_t (thesis: not given).
      x_low, x_high: (n,) state limits (±inf for none; joint ranges on the angle entries).
      x_weight: () w_x of the joint-limit penalty.
    """

    u_low: jax.Array
    u_high: jax.Array
    u_weight: jax.Array
    x_low: jax.Array
    x_high: jax.Array
    x_weight: jax.Array


def make_limits(
    n_state: int,
    n_control: int,
    *,
    u_low: npt.ArrayLike | None = None,
    u_high: npt.ArrayLike | None = None,
    u_weight: float = 1e3,
    x_low: npt.ArrayLike | None = None,
    x_high: npt.ArrayLike | None = None,
    x_weight: float = 1e3,
    dtype: DTypeLike | None = None,
) -> Limits:
    """A :class:`Limits` with ±inf where a bound is not given; checks shapes and order.

    dtype: float dtype of every field; default: JAX's default float, float64 under
    ``jax_enable_x64`` (resolved at call time).
    """

    def vec(name, v, n, fill):
        if v is None:
            return np.full((n,), fill, float)
        a = host_real_array(name, v)
        if a.shape not in ((), (n,)):
            raise ValueError(f"{name} has shape {a.shape}; expected () or ({n},)")
        a = np.broadcast_to(a, (n,)).copy()
        if np.any(np.isnan(a) | (a == -fill)):  # NaN, or a lower bound of +inf / an upper one of −inf
            raise ValueError(f"{name}={a.tolist()} must be numbers, ±inf only for no bound ({fill} here)")
        return a

    ul, uh = vec("u_low", u_low, n_control, -np.inf), vec("u_high", u_high, n_control, np.inf)
    xl, xh = vec("x_low", x_low, n_state, -np.inf), vec("x_high", x_high, n_state, np.inf)
    if np.any(ul > uh):
        raise ValueError(f"u_low={ul.tolist()} must be ≤ u_high={uh.tolist()}")
    if np.any(xl > xh):
        raise ValueError(f"x_low={xl.tolist()} must be ≤ x_high={xh.tolist()}")
    for name, w in (("u_weight", u_weight), ("x_weight", x_weight)):
        check_float(name, w, 0.0, low_open=False)
    dtype = jnp.result_type(float) if dtype is None else dtype
    c = lambda name, v: real_scalar_or_array(name, v, dtype)  # noqa: E731  (1e39 overflows float32)
    return Limits(
        c("u_low", ul),
        c("u_high", uh),
        c("u_weight", u_weight),
        c("x_low", xl),
        c("x_high", xh),
        c("x_weight", x_weight),
    )


@pytree_dataclass
class Controller:
    """Time-varying linear controller u_t = o_t + O_t x_t.

    Attributes:
      offsets: (T, m) o_t.
      gains: (T, m, n) O_t.
    """

    offsets: jax.Array
    gains: jax.Array

    def __call__(self, x: jax.Array, t: jax.Array) -> jax.Array:
        """(m,) control at step t (clamped to [0, T − 1]) for the state x (n,)."""
        i = jnp.clip(t, 0, self.offsets.shape[0] - 1)
        return self.offsets[i] + self.gains[i] @ x


@pytree_dataclass
class Plan:
    """What :func:`solve` returns.

    Attributes:
      controller: the damped controller (ô, Ô) of the last iteration, as executed.
      states: (T + 1, n) its rollout from x₀ on the model the solver rolls out on (the last
        linearisation point): the linearised model for ``rollout="linearized"``, F for
        ``"nonlinear"``.
      controls: (T, m) its controls along ``states``.
      cost: () intrinsic cost L of that rollout (limit penalties included).
      costs: (max_iterations,) L after each iteration (NaN after the stop and for a rejected iterate).
      iterations: int32 () iterations run.
      converged: () bool, the tolerance was met.
      nonfinite: () bool, an iteration produced non-finite numbers (it was rejected, see the module docstring).
      stalled: () bool, ``rollout="nonlinear"`` only: no step size of the line search kept the
        cost from rising, and the solve stopped at the last accepted iterate.
      executed_states: (T + 1, n) the controller executed on the dynamics F from x₀ (no noise,
        no clipping): what the plan does on the real system (= ``states`` for ``"nonlinear"``).
      executed_controls: (T, m) its controls.
      executed_cost: () its intrinsic cost (= ``cost`` for ``"nonlinear"``).
      belief_mean: (T + 1, n) belief means of the last iteration (zeros unless ``Config.belief``).
      belief_cov: (T + 1, n, n) belief covariances (zeros unless ``Config.belief``).
    """

    controller: Controller
    states: jax.Array
    controls: jax.Array
    cost: jax.Array
    costs: jax.Array
    iterations: jax.Array
    converged: jax.Array
    nonfinite: jax.Array
    stalled: jax.Array
    executed_states: jax.Array
    executed_controls: jax.Array
    executed_cost: jax.Array
    belief_mean: jax.Array
    belief_cov: jax.Array


def euler(derivative: Callable[[jax.Array, jax.Array], jax.Array], dt: float) -> Dynamics:
    """Discrete dynamics F(x, u) = x + Δt f(x, u) of a continuous model ẋ = f(x, u) (thesis Eq. 8.12)."""

    def step(x, u):
        return x + dt * derivative(x, u)

    return step


# ---------------------------------------------------------------------------------------
# One iteration's pieces


def _sym(a: jax.Array) -> jax.Array:
    return 0.5 * (a + jnp.swapaxes(a, -1, -2))


def _linearize(dynamics: Dynamics, xs: jax.Array, us: jax.Array):
    """A (T, n, n), B (T, n, m), a (T, n) of Eq. 8.12 along (x̂_{0:T−1}, û_{0:T−1})."""

    def one(x, u):
        f = dynamics(x, u)
        A, B = jax.jacfwd(dynamics, argnums=(0, 1))(x, u)
        return A, B, f - A @ x - B @ u

    return jax.vmap(one)(xs[:-1], us)


def _switched(values, low, high, weight):
    """Diagonal precision (…, k, k) and linear term (…, k) of w·(violation)², on where violated."""
    above, below = values > high, values < low
    w_hi, w_lo = jnp.where(above, weight, 0.0), jnp.where(below, weight, 0.0)
    precision = jax.vmap(jnp.diag)(w_hi + w_lo)
    linear = w_hi * jnp.where(above, high, 0.0) + w_lo * jnp.where(below, low, 0.0)
    return precision, linear


def _expand_cost(cost: Cost, xs: jax.Array, us: jax.Array, limits: Limits | None):
    """Canonical cost terms along the trajectory (module docstring).

    Returns:
      R (T + 1, n, n), r (T + 1, n), H (T, m, m), h (T, m), with the limit penalties switched
      on where the current x̂ / û violate the limits.
    """
    n_steps = us.shape[0]
    u_all = jnp.concatenate([us, jnp.zeros_like(us[:1])], axis=0)  # u_T = 0: only its state part is used
    ts = jnp.arange(n_steps + 1, dtype=jnp.int32)

    def one(x, u, t):
        gx, gu = jax.grad(cost, argnums=(0, 1))(x, u, t)
        hxx = jax.hessian(cost, argnums=0)(x, u, t)
        huu = jax.hessian(cost, argnums=1)(x, u, t)
        R, H = _sym(0.5 * hxx), _sym(0.5 * huu)
        return R, R @ x - 0.5 * gx, H, H @ u - 0.5 * gu

    R, r, H, h = jax.vmap(one)(xs, u_all, ts)
    H, h = H[:-1], h[:-1]
    if limits is not None:
        # Eq. 8.17: H^U, H^L diagonal, w_u where the current control violates the limit.
        H_lim, h_lim = _switched(us, limits.u_low[None], limits.u_high[None], limits.u_weight)
        H, h = H + H_lim, h + h_lim
        # c^q_t: the same switched penalty on the state (joint limits).
        R_lim, r_lim = _switched(xs, limits.x_low[None], limits.x_high[None], limits.x_weight)
        R, r = R + R_lim, r + r_lim
    return R, r, H, h


def _penalty(limits: Limits | None, xs: jax.Array, us: jax.Array) -> jax.Array:
    """() the limit penalties Σ w (violation)² along a trajectory (part of the intrinsic cost)."""
    if limits is None:
        return jnp.zeros((), xs.dtype)
    du = jnp.maximum(us - limits.u_high[None], 0.0) + jnp.maximum(limits.u_low[None] - us, 0.0)
    dx = jnp.maximum(xs - limits.x_high[None], 0.0) + jnp.maximum(limits.x_low[None] - xs, 0.0)
    return limits.u_weight * jnp.sum(du**2) + limits.x_weight * jnp.sum(dx**2)


def intrinsic_cost(cost: Cost, xs: jax.Array, us: jax.Array, limits: Limits | None = None) -> jax.Array:
    """() L = Σ_{t<T} c_t(x_t, u_t) + c_T(x_T, 0) + limit penalties (xs (T + 1, n), us (T, m))."""
    n_steps = us.shape[0]
    u_all = jnp.concatenate([us, jnp.zeros_like(us[:1])], axis=0)
    ts = jnp.arange(n_steps + 1, dtype=jnp.int32)
    return jnp.sum(jax.vmap(cost)(xs, u_all, ts)) + _penalty(limits, xs, us)


def _message_step(V, v, A_t, B_t, a_t, H_t, h_t, R_next, r_next, Q, elements: bool = False):
    """One backward step (Eqs. 8.22–8.26) from the message (V, v) at t + 1 to t.

    Args:
      V, v: (n, n), (n,) the backward message β_{t+1} = N[x | v, V] (V = 0, v = 0 for an element).
      A_t, B_t, a_t: (n, n), (n, m), (n,) the linearised dynamics at t.
      H_t, h_t: (m, m), (m,) Ĥ_t and h_t (limit penalties included).
      R_next, r_next: (n, n), (n,) the cost terms φ_{t+1}.
      Q: (n, n) planning noise.
      elements: also return the parallel-scan element of step t (see :func:`_backward_parallel`).

    Returns:
      o (m,), O (m, n), V_t (n, n), v_t (n,), and with ``elements`` the element's
      (Ã (n, n), b̃ (n,), C (n, n)).
    """
    n = A_t.shape[-1]
    eye = jnp.eye(n, dtype=A_t.dtype)
    Vbar, vbar = V + R_next, v + r_next
    # Controller, Eqs. 8.25–8.26: V* = (I + V̄Q)⁻¹ V̄ and w* = V* V̄⁻¹ v̄ = (I + V̄Q)⁻¹ v̄.
    G = jnp.linalg.solve(eye + Vbar @ Q, jnp.concatenate([Vbar, vbar[:, None]], axis=1))
    Vstar, wstar = _sym(G[:, :n]), G[:, n]
    BtV = B_t.T @ Vstar  # (m, n)
    M = _sym(BtV @ B_t + H_t)
    rhs = [(B_t.T @ wstar - BtV @ a_t + h_t)[:, None], -BtV @ A_t, BtV, h_t[:, None]]
    if elements:
        rhs.append(B_t.T)
    sol = jnp.linalg.solve(M, jnp.concatenate(rhs, axis=1))
    o_t, O_t, MinvBtV, Minvh = sol[:, 0], sol[:, 1 : n + 1], sol[:, n + 1 : 2 * n + 1], sol[:, 2 * n + 1]
    # Backward message, Eqs. 8.22–8.24, through the Woodbury identity with the controller's M:
    # W := (Q̄ + V̄⁻¹)⁻¹ = (V*⁻¹ + B Ĥ⁻¹ Bᵀ)⁻¹ = V* − V*B M⁻¹ BᵀV*, and
    # (Q̄ + V̄⁻¹)⁻¹ V̄⁻¹ v̄ = (I − V*B M⁻¹ Bᵀ) w*. Only the m × m matrix M is inverted (the
    # Riccati form), and Ĥ⁻¹ never appears: W â = W a + V*B M⁻¹ h (as W B = V*B M⁻¹ Ĥ), so a
    # tiny Ĥ (cheap control) does not put its 1/Ĥ scale into â or Q̄ (float32 would lose it).
    W = _sym(Vstar - BtV.T @ MinvBtV)
    msg = wstar - MinvBtV.T @ (B_t.T @ wstar + h_t) - W @ a_t
    V_t = _sym(A_t.T @ W @ A_t)
    v_t = A_t.T @ msg
    if not elements:
        return o_t, O_t, V_t, v_t
    # The element's conditional x_{t+1} | x_t, φ_{t+1} ~ N(Ã x_t + b̃, C), from the prior
    # N(A x_t + â, Q̄) and the information (r_{t+1}, R_{t+1}): with Q̄W = QW + B M⁻¹ BᵀV*,
    # Ã = (I − Q̄W) A, b̃ = (I − Q̄W) a + (I − QV*) B M⁻¹ h + C r, C = (I − Q̄W) Q + (I − QV*) B M⁻¹ Bᵀ.
    MinvBt = sol[:, 2 * n + 2 :]
    gain = eye - Q @ W - B_t @ MinvBtV  # I − Q̄W
    noise = eye - Q @ Vstar  # I − QV*
    C = _sym(gain @ Q + noise @ B_t @ MinvBt)
    A_el = gain @ A_t
    b_el = gain @ a_t + noise @ (B_t @ Minvh) + C @ r_next
    return o_t, O_t, V_t, v_t, A_el, b_el, C


def _combine(earlier, later):
    """The associative operator of the backward elements, (Ã, b̃, C, η, J) (Särkkä & García-Fernández).

    An element e_{k:i} holds the conditional x_i | x_k ~ N(Ã x_k + b̃, C) given φ_{k+1 … i}, and
    the information N[x_k | η, J] those terms carry about x_k (a backward message). With
    Z = (I + C_k J_i)⁻¹ (k the earlier element, i the later one):

      Ã = Ã_i Z Ã_k,  b̃ = Ã_i Z (b̃_k + C_k η_i) + b̃_i,  C = Ã_i Z C_k Ã_iᵀ + C_i,
      η = Ã_kᵀ Zᵀ (η_i − J_i b̃_k) + η_k,  J = Ã_kᵀ Zᵀ J_i Ã_k + J_k.

    Batched over a leading axis (``jax.lax.associative_scan`` calls it on slices).
    """
    Ak, bk, Ck, etak, Jk = earlier
    Ai, bi, Ci, etai, Ji = later
    n = Ak.shape[-1]
    mT = lambda x: jnp.swapaxes(x, -1, -2)  # noqa: E731
    K = Ck @ Ji + jnp.eye(n, dtype=Ak.dtype).reshape((1,) * (Ck.ndim - 2) + (n, n))  # batched I + C_k J_i
    # one LU of K for both solves, K X = … and Kᵀ Y = … (half the factorisations of two solves,
    # and a much smaller program: the scan unrolls this operator 2 log₂ T times)
    lu, _, perm = jax.lax.linalg.lu(K)
    X = _lu_solve(lu, perm, jnp.concatenate([Ak, (bk + _mv(Ck, etai))[..., None], Ck @ mT(Ai)], axis=-1))
    Y = _lu_solve(lu, perm, jnp.concatenate([(etai - _mv(Ji, bk))[..., None], Ji @ Ak], axis=-1), transpose=True)
    A = Ai @ X[..., :n]
    b = _mv(Ai, X[..., n]) + bi
    C = _sym(Ai @ X[..., n + 1 :] + Ci)
    eta = _mv(mT(Ak), Y[..., 0]) + etak
    J = _sym(mT(Ak) @ Y[..., 1:] + Jk)
    return A, b, C, eta, J


def _lu_solve(lu, perm, b, transpose: bool = False):
    """X with K X = b (or Kᵀ X = b) from ``jax.lax.linalg.lu(K)``: P K = L U, perm the rows of P.

    Batched over leading axes: lu (…, n, n), perm (…, n), b (…, n, k).
    """
    solve = jax.lax.linalg.triangular_solve
    if not transpose:  # K = Pᵀ L U: X = U⁻¹ L⁻¹ P b
        pb = jnp.take_along_axis(b, perm[..., None], axis=-2)
        y = solve(lu, pb, left_side=True, lower=True, unit_diagonal=True)
        return solve(lu, y, left_side=True, lower=False)
    # Kᵀ = Uᵀ Lᵀ P: X = Pᵀ L⁻ᵀ U⁻ᵀ b
    y = solve(lu, b, left_side=True, lower=False, transpose_a=True)
    z = solve(lu, y, left_side=True, lower=True, unit_diagonal=True, transpose_a=True)
    inverse = jnp.argsort(perm, axis=-1)
    return jnp.take_along_axis(z, inverse[..., None], axis=-2)


def _mv(M, x):
    """Batched matrix–vector product (…, i, j) (…, j) -> (…, i)."""
    return jnp.einsum("...ij,...j->...i", M, x)


def _backward(A, B, a, R, r, H, h, q):
    """Backward messages and the controller (Eqs. 8.22–8.26), t = T − 1 … 0, one step at a time.

    Returns:
      o (T, m), O (T, m, n), V (T + 1, n, n), v (T + 1, n) (V_T = 0, v_T = 0).
    """
    n = A.shape[-1]
    Q = jnp.diag(q)

    def step(carry, inputs):
        V, v = carry
        o_t, O_t, V_t, v_t = _message_step(V, v, *inputs, Q)
        return (V_t, v_t), (o_t, O_t, V_t, v_t)

    zeros = (jnp.zeros((n, n), A.dtype), jnp.zeros((n,), A.dtype))  # V_T = 0, v_T = 0
    _, (o, O, V, v) = jax.lax.scan(step, zeros, (A, B, a, H, h, R[1:], r[1:]), reverse=True)
    V = jnp.concatenate([V, zeros[0][None]], axis=0)
    v = jnp.concatenate([v, zeros[1][None]], axis=0)
    return o, O, V, v


def _backward_parallel(A, B, a, R, r, H, h, q):
    """:func:`_backward` as a parallel-in-time scan (Särkkä & García-Fernández 2021, 2023).

    Step t's element is :func:`_message_step` from the zero message (β_{t+1} = 1): its (J, η) is
    the information φ_{t+1} carries about x_t through the transition, its (Ã, b̃, C) the
    conditional of x_{t+1}. The suffix combinations e_t ⊕ … ⊕ e_{T−1} (:func:`_combine`, one
    ``associative_scan``, O(log T) depth) are the backward messages (V_t, v_t) = (J, η); the
    controller then follows at every t at once. Same returns as :func:`_backward`.
    """
    n = A.shape[-1]
    Q = jnp.diag(q)
    zeros = (jnp.zeros((n, n), A.dtype), jnp.zeros((n,), A.dtype))
    one = lambda *inputs: _message_step(*zeros, *inputs, Q, elements=True)  # noqa: E731
    _, _, J, eta, A_el, b_el, C = jax.vmap(one)(A, B, a, H, h, R[1:], r[1:])
    # reverse=True hands the operator (suffix so far, next earlier element)
    _, _, _, v, V = jax.lax.associative_scan(lambda lt, er: _combine(er, lt), (A_el, b_el, C, eta, J), reverse=True)
    V = jnp.concatenate([V, zeros[0][None]], axis=0)
    v = jnp.concatenate([v, zeros[1][None]], axis=0)
    step = lambda *inputs: _message_step(*inputs, Q)[:2]  # noqa: E731
    o, O = jax.vmap(step)(V[1:], v[1:], A, B, a, H, h, R[1:], r[1:])
    return o, O, V, v


def _transition(A, B, a, H, h, q):
    """Q̄ (T, n, n) and â (T, n) of Eq. 8.18 (the controls integrated out), for the forward messages."""
    Q = jnp.diag(q)

    def one(A_t, B_t, a_t, H_t, h_t):
        sol = jnp.linalg.solve(H_t, jnp.concatenate([B_t.T, h_t[:, None]], axis=1))  # Ĥ⁻¹ [Bᵀ, h]
        return Q + B_t @ sol[:, :-1], a_t + B_t @ sol[:, -1]

    return jax.vmap(one)(A, B, a, H, h)


def _forward(A, Qbar, ahat, R, r, x0, s0_precision):
    """Forward messages (Eqs. 8.19–8.21, corrected form): S (T + 1, n, n), s (T + 1, n)."""
    n = A.shape[-1]
    S0 = s0_precision * jnp.eye(n, dtype=A.dtype)

    def step(carry, inputs):
        S, s = carry
        A_t, Qbar_t, ahat_t, R_t, r_t = inputs
        Sbar, sbar = S + R_t, s + r_t
        chol = jnp.linalg.cholesky(_sym(Sbar))
        cov = jax.scipy.linalg.cho_solve((chol, True), jnp.eye(n, dtype=A.dtype))
        mean = cov @ sbar
        Sigma = _sym(A_t @ cov @ A_t.T + Qbar_t)
        S_next = _sym(jnp.linalg.inv(Sigma))
        s_next = S_next @ (A_t @ mean + ahat_t)
        return (S_next, s_next), (S_next, s_next)

    _, (S, s) = jax.lax.scan(step, (S0, S0 @ x0), (A, Qbar, ahat, R[:-1], r[:-1]))
    return jnp.concatenate([S0[None], S], 0), jnp.concatenate([(S0 @ x0)[None], s], 0)


def _rollout_nonlinear(dynamics: Dynamics, offsets, gains, x0):
    """The controller u_t = o_t + O_t x_t executed on F from x₀: xs (T + 1, n), us (T, m)."""

    def step(x, inputs):
        o_t, O_t = inputs
        u = o_t + O_t @ x
        x_next = dynamics(x, u)
        return x_next, (x_next, u)

    _, (xs, us) = jax.lax.scan(step, x0, (offsets, gains))
    return jnp.concatenate([x0[None], xs], axis=0), us


def _rollout_linearized(A, B, a, offsets, gains, x0):
    """The controller rolled out on the linearised model, one step at a time: xs (T + 1, n), us (T, m)."""

    def step(x, inputs):
        A_t, B_t, a_t, o_t, O_t = inputs
        u = o_t + O_t @ x
        x_next = A_t @ x + a_t + B_t @ u
        return x_next, (x_next, u)

    _, (xs, us) = jax.lax.scan(step, x0, (A, B, a, offsets, gains))
    return jnp.concatenate([x0[None], xs], axis=0), us


def _rollout_linearized_parallel(A, B, a, offsets, gains, x0):
    """:func:`_rollout_linearized` as a parallel-in-time scan.

    The closed loop is affine, x_{t+1} = (A_t + B_t O_t) x_t + (a_t + B_t o_t); the prefix
    compositions of these maps (``associative_scan``, O(log T) depth) give every x_t from x₀.
    """
    closed = A + B @ gains
    shift = a + _mv(B, offsets)

    def compose(earlier, later):
        (M1, c1), (M2, c2) = earlier, later
        return M2 @ M1, _mv(M2, c1) + c2

    maps, shifts = jax.lax.associative_scan(compose, (closed, shift))
    xs = jnp.concatenate([x0[None], _mv(maps, x0[None]) + shifts], axis=0)
    us = offsets + _mv(gains, xs[:-1])
    return xs, us


# ---------------------------------------------------------------------------------------
# The solver


def _check(x0, states, controls):
    if x0.ndim != 1:
        raise ValueError(f"x0 has shape {x0.shape}; expected (n,)")
    n = x0.shape[0]
    if controls.ndim != 2 or controls.shape[0] < 1:
        raise ValueError(f"controls has shape {controls.shape}; expected (T, m) with T ≥ 1")
    if states.shape != (controls.shape[0] + 1, n):
        raise ValueError(
            f"states has shape {states.shape}; expected (T + 1, n) = {(controls.shape[0] + 1, n)} "
            f"(T from controls {controls.shape}, n from x0 {x0.shape})"
        )


def solve(
    config: Config,
    params: Params,
    dynamics: Dynamics,
    cost: Cost,
    x0: jax.Array,
    states: jax.Array,
    controls: jax.Array,
    limits: Limits | None = None,
    linearization: Callable[[jax.Array, jax.Array], tuple[jax.Array, jax.Array, jax.Array]] | None = None,
) -> Plan:
    """Plan with AICO (Algorithm 2) from x₀, starting at the trajectory (states, controls).

    Args:
      config: static settings.
      params: :class:`Params` (state dimension n).
      dynamics: ``F(x (n,), u (m,)) -> x_next (n,)``, discrete, differentiable (e.g. a task's
        integrator step, or :func:`euler` of a continuous model, or a learned model).
      cost: ``c(x (n,), u (m,), t () int32) -> ()``, t = 0 … T; at t = T it is called with u = 0
        and only its state part is used. Its second-order expansion must have Ĥ ≻ 0 and R ⪰ 0.
      x0: (n,) start state (its cost term is constant).
      states: (T + 1, n) initial linearisation states x̂ (e.g. the direct path through the via-points).
      controls: (T, m) initial linearisation controls û.
      limits: optional :class:`Limits`.
      linearization: optional ``(xs (T, n), us (T, m)) -> (A (T, n, n), B (T, n, m), a (T, n))``
        replacing the autodiff Jacobians of ``dynamics`` (e.g. a learned LWR model's local
        slopes for all T points in one batched fit, thesis §8.4).

    Returns:
      :class:`Plan`. Jittable (``config``, ``dynamics`` and ``cost`` static) and vmappable over
      any array argument (cost parameters closed over in ``cost`` vmap with it).
    """
    x0, states, controls = real_array("x0", x0), real_array("states", states), real_array("controls", controls)
    _check(x0, states, controls)
    if not jnp.issubdtype(x0.dtype, jnp.floating):  # integer or bool inputs plan in the default float
        x0 = x0.astype(jnp.result_type(float))
    states, controls = states.astype(x0.dtype), controls.astype(x0.dtype)
    for name, value in (("x0", x0), ("states", states), ("controls", controls)):
        check_finite(name, value)  # concrete values only: a NaN start plans NaN
    if params.planning_noise.shape != x0.shape:
        raise ValueError(f"params.planning_noise has shape {params.planning_noise.shape}; expected {x0.shape}")
    n_steps, (n, m) = controls.shape[0], (x0.shape[0], controls.shape[1])
    dtype = x0.dtype
    # the plan's dtype is x0's; parameters built from Python floats under jax_enable_x64 are float64
    params = jax.tree.map(lambda v: v.astype(dtype) if jnp.issubdtype(v.dtype, jnp.floating) else v, params)
    states = states.at[0].set(x0)
    parallel = config.parallel_in_time(dtype)
    backward = _backward_parallel if parallel else (backward_sqrt if config.square_root(dtype) else _backward)
    rollout_linearized = _rollout_linearized_parallel if parallel else _rollout_linearized
    nonlinear = config.rollout == "nonlinear"

    def linearize(xs, us):
        A, B, a = _linearize(dynamics, xs, us) if linearization is None else linearization(xs[:-1], us)
        R, r, H, h = _expand_cost(cost, xs, us, limits)
        # the plan's dtype is x0's: under jax_enable_x64 a cost or model that closes over float64
        # constants (Python floats) would otherwise mix dtypes in the sweeps' scan carries
        return tuple(v.astype(dtype) for v in (A, B, a, R, r, H, h))

    def attempt(lin, oh, Oh, o, O, eta):
        """The damped controller at step size η, its rollout, cost and finiteness."""
        A, B, a = lin[:3]
        oh_new, Oh_new = (1 - eta) * oh + eta * o, (1 - eta) * Oh + eta * O
        if nonlinear:
            xs_new, us_new = _rollout_nonlinear(dynamics, oh_new, Oh_new, x0)
        else:
            xs_new, us_new = rollout_linearized(A, B, a, oh_new, Oh_new, x0)
        L = intrinsic_cost(cost, xs_new, us_new, limits).astype(dtype)
        finite = jnp.isfinite(L) & jnp.all(jnp.isfinite(xs_new)) & jnp.all(jnp.isfinite(Oh_new))
        finite = finite & jnp.all(jnp.isfinite(oh_new))
        return (xs_new, us_new, oh_new, Oh_new, L), finite

    def line_search(lin, oh, Oh, o, O, eta0, accepted, L_prev):
        """Nonlinear rollout: halve η until the cost does not rise (beyond the tolerance) and is finite.

        Before the first accepted iterate (no controller has been executed yet) any finite
        candidate is taken. Returns the candidate, whether it was accepted, and whether a
        non-finite candidate was met.
        """
        allowed = L_prev + params.tolerance * jnp.abs(L_prev)

        def cond(c):
            return (c[0] < _LINE_SEARCH_STEPS) & ~c[1]

        def body(c):
            j, _, met_nonfinite, _ = c
            cand, finite = attempt(lin, oh, Oh, o, O, eta0 * 0.5 ** j.astype(dtype))
            ok = finite & (~accepted | (cand[-1] <= allowed))
            return j + 1, ok, met_nonfinite | ~finite, cand

        blank = (jnp.zeros_like(states), jnp.zeros_like(controls), oh, Oh, jnp.zeros((), dtype))
        c0 = (jnp.zeros((), jnp.int32), jnp.zeros((), bool), jnp.zeros((), bool), blank)
        _, ok, met_nonfinite, cand = jax.lax.while_loop(cond, body, c0)
        return cand, ok, met_nonfinite

    def body(carry):
        k, _, converged, nonfinite, stalled, accepted, scale, xs, us, oh, Oh, L_prev, history = carry
        lin = linearize(xs, us)
        o, O, _, _ = backward(*lin[:3], *lin[3:], params.planning_noise)
        eta0 = jnp.where(accepted, params.damping, 1.0) * scale
        if nonlinear:
            # iLQR's line search: u_t = û_t + η k_t + O_t (x_t − x̂_t) with the new gains, k_t =
            # o_t + O_t x̂_t − û_t; η → 0 retraces the current trajectory (blending the old gains
            # in as well, as the linearised mode does, is not a descent direction in general).
            base = us - jnp.einsum("tij,tj->ti", O, xs[:-1])
            cand, ok, met_nonfinite = line_search(lin, base, O, o, O, eta0, accepted, L_prev)
            exhausted = ~ok  # no step size lowered the cost: stop at the last accepted iterate
            stalled = stalled | (~ok & accepted)
        else:
            cand, ok = attempt(lin, oh, Oh, o, O, eta0)
            met_nonfinite = ~ok
            # A non-finite iterate is rejected and the step η halved (the solve stops after ten rejections).
            scale = jnp.where(ok, scale, 0.5 * scale)
            exhausted = scale < 2.0**-10
        L = cand[-1]
        conv = accepted & ok & (jnp.abs(L - L_prev) <= params.tolerance * jnp.maximum(jnp.abs(L), 1e-30))
        xs, us, oh, Oh, L_prev = jax.tree.map(lambda new, old: jnp.where(ok, new, old), cand, (xs, us, oh, Oh, L_prev))
        history = history.at[k].set(jnp.where(ok, L, jnp.nan))
        done = conv | exhausted
        return (k + 1, done, converged | conv, nonfinite | met_nonfinite, stalled, accepted | ok, scale,
                xs, us, oh, Oh, L_prev, history)  # fmt: skip

    carry0 = (
        jnp.zeros((), jnp.int32),
        jnp.zeros((), bool),
        jnp.zeros((), bool),
        jnp.zeros((), bool),
        jnp.zeros((), bool),
        jnp.zeros((), bool),
        jnp.ones((), dtype),
        states,
        controls,
        jnp.zeros((n_steps, m), dtype),
        jnp.zeros((n_steps, m, n), dtype),
        intrinsic_cost(cost, states, controls, limits),
        jnp.full((config.max_iterations,), jnp.nan, dtype),
    )
    if config.loop == "while":
        carry = jax.lax.while_loop(lambda c: (c[0] < config.max_iterations) & ~c[1], body, carry0)
    else:  # a fixed count of iterations; a finished problem's carry passes through unchanged
        masked = lambda c, _: (jax.lax.cond(c[1], lambda c: c, body, c), None)  # noqa: E731
        carry, _ = jax.lax.scan(masked, carry0, None, length=config.max_iterations)
    _, _, converged, nonfinite, stalled, _, _, xs, us, oh, Oh, L, history = carry
    k = carry[0]  # a masked iteration does not count
    if nonlinear:
        executed_states, executed_controls, executed_cost = xs, us, L
    else:
        executed_states, executed_controls = _rollout_nonlinear(dynamics, oh, Oh, x0)
        executed_cost = intrinsic_cost(cost, executed_states, executed_controls, limits)
    if config.belief:
        A, B, a, R, r, H, h = linearize(xs, us)
        _, _, V, v = backward(A, B, a, R, r, H, h, params.planning_noise)
        Qbar, ahat = _transition(A, B, a, H, h, params.planning_noise)
        S, s = _forward(A, Qbar, ahat, R, r, x0, params.initial_precision)
        precision = _sym(S + V + R)
        cov = jax.vmap(jnp.linalg.inv)(precision)
        mean = jnp.einsum("tij,tj->ti", cov, s + v + r)
    else:
        mean, cov = jnp.zeros((n_steps + 1, n), dtype), jnp.zeros((n_steps + 1, n, n), dtype)
    return Plan(
        controller=Controller(offsets=oh, gains=Oh),
        states=xs,
        controls=us,
        cost=L,
        costs=history,
        iterations=k,
        converged=converged,
        nonfinite=nonfinite,
        stalled=stalled,
        executed_states=executed_states,
        executed_controls=executed_controls,
        executed_cost=executed_cost,
        belief_mean=mean,
        belief_cov=cov,
    )


def map_problems(fn: Callable, problems, batching: str = "auto", mesh: Any = None):
    """``fn`` over the leading axis of the pytree ``problems`` (e.g. one :func:`solve` per sample).

    ``batching``: ``"vmap"`` solves all problems in lock-step (a batched ``while_loop`` runs
    until its last problem converges: B × the slowest problem's iterations of work, in
    parallel), ``"map"`` one after another (``lax.map``: each problem stops at its own
    iteration count, Σ_b iterations_b of work, in sequence), ``"auto"``: ``"map"`` where JAX's
    default backend is the CPU (one core gains little from lock-step), else ``"vmap"``.

    ``mesh`` (``"auto"``, None or a 1-D :class:`jax.sharding.Mesh`): the problems sharded over its
    devices (:func:`mpjax.sharding.map_rows`; ``"map"`` is then one ``lax.map`` per device over its
    block, the blocks in lock-step row by row). A plan's floats equal the unsharded ones to
    rounding (float32 rtol ≈ 10⁻⁵; an iteration count may differ by one where a rounding
    difference crosses the stopping tolerance).
    """
    if batching not in BATCHINGS:
        raise ValueError(f"batching={batching!r} is not known; allowed: {', '.join(BATCHINGS)}")
    if batching == "auto":
        batching = "map" if jax.default_backend() == "cpu" else "vmap"
    return sharding.map_rows(fn, problems, mesh, batching)


def controller_policy(controller: Controller, obs: jax.Array, t: jax.Array, key: Key) -> jax.Array:
    """Rollout-engine policy u_t = o_t + O_t x_t, x_t the first n entries of the observation."""
    n = controller.gains.shape[-1]
    return controller(obs[:n], t)


def straight_line(x0: jax.Array, waypoints: jax.Array, steps: jax.Array, n_steps: int) -> jax.Array:
    """(T + 1, n) piecewise-linear path x₀ → waypoints[0] at steps[0] → … (for initial trajectories).

    Args:
      x0: (n,) start.
      waypoints: (N, n) states to pass.
      steps: (N,) int steps at which they are reached (increasing, last ≤ T).
      n_steps: T.
    """
    knots_t = jnp.concatenate([jnp.zeros((1,), steps.dtype), steps]).astype(x0.dtype)
    knots_x = jnp.concatenate([x0[None], waypoints], axis=0)
    t = jnp.arange(n_steps + 1, dtype=x0.dtype)
    return jax.vmap(lambda col: jnp.interp(t, knots_t, col), in_axes=1, out_axes=1)(knots_x)
