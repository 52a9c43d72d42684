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

References: M. Toussaint (2009), Robot trajectory optimization using approximate inference,
ICML; G. Neumann (2012), thesis Ch. 8 and its appendix "Approximate Inference Control"
(Algorithm 2).
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
import numpy.typing as npt
from jax.typing import DTypeLike

from mpjax._struct import config_dataclass, pytree_dataclass
from mpjax.types import Key

ROLLOUTS = ("linearized", "nonlinear")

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
    """

    max_iterations: int = 50
    rollout: str = "linearized"
    belief: bool = False

    def __post_init__(self) -> None:
        it = self.max_iterations
        if isinstance(it, bool) or not isinstance(it, int | np.integer) or it < 1:
            raise ValueError(f"aico.Config.max_iterations={it!r} must be an integer ≥ 1")
        if self.rollout not in ROLLOUTS:
            raise ValueError(f"aico.Config.rollout={self.rollout!r} is not known; allowed: {', '.join(ROLLOUTS)}")
        if not isinstance(self.belief, bool | np.bool_):
            raise ValueError(f"aico.Config.belief={self.belief!r} must be True or False")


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
    if not 0.0 < float(damping) <= 1.0:
        raise ValueError(f"damping={damping!r} must be in (0, 1]")
    if float(tolerance) < 0:
        raise ValueError(f"tolerance={tolerance!r} must be ≥ 0")
    q = np.broadcast_to(np.asarray(planning_noise, float), (n_state,))
    if np.any(q < 0):
        raise ValueError(f"planning_noise={planning_noise!r} must be ≥ 0")
    dtype = jnp.result_type(float) if dtype is None else dtype
    return Params(
        damping=jnp.asarray(damping, dtype),
        tolerance=jnp.asarray(tolerance, dtype),
        planning_noise=jnp.asarray(q, dtype),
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
        a = np.full((n,), fill, float) if v is None else np.broadcast_to(np.asarray(v, float), (n,)).copy()
        if a.shape != (n,):
            raise ValueError(f"{name} has shape {np.shape(v)}; expected ({n},)")
        return a

    ul, uh = vec("u_low", u_low, n_control, -np.inf), vec("u_high", u_high, n_control, np.inf)
    xl, xh = vec("x_low", x_low, n_state, -np.inf), vec("x_high", x_high, n_state, np.inf)
    if np.any(ul > uh):
        raise ValueError(f"u_low={ul.tolist()} must be ≤ u_high={uh.tolist()}")
    if np.any(xl > xh):
        raise ValueError(f"x_low={xl.tolist()} must be ≤ x_high={xh.tolist()}")
    for name, w in (("u_weight", u_weight), ("x_weight", x_weight)):
        if not float(w) >= 0:
            raise ValueError(f"{name}={w!r} must be ≥ 0")
    dtype = jnp.result_type(float) if dtype is None else dtype
    c = lambda v: jnp.asarray(v, dtype)  # noqa: E731
    return Limits(c(ul), c(uh), c(u_weight), c(xl), c(xh), c(x_weight))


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
      states: (T + 1, n) its rollout from x₀ (the last linearisation point).
      controls: (T, m) its controls along ``states``.
      cost: () intrinsic cost L of that rollout (limit penalties included).
      costs: (max_iterations,) L after each iteration (NaN after the stop).
      iterations: int32 () iterations run.
      converged: () bool, the tolerance was met.
      nonfinite: () bool, an iteration produced non-finite numbers (it was rejected, see the module docstring).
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


def _backward(A, B, a, R, r, H, h, q):
    """Backward messages and the controller (Eqs. 8.22–8.26), t = T − 1 … 0.

    Returns:
      o (T, m), O (T, m, n), Qbar (T, n, n), ahat (T, n) (the last two for the forward pass).
    """
    n = A.shape[-1]
    eye = jnp.eye(n, dtype=A.dtype)
    Q = jnp.diag(q)

    def step(carry, inputs):
        V, v = carry
        A_t, B_t, a_t, H_t, h_t, R_next, r_next = inputs
        Vbar, vbar = V + R_next, v + r_next
        Hinv = jnp.linalg.solve(H_t, jnp.concatenate([B_t.T, h_t[:, None]], axis=1))  # Ĥ⁻¹ [Bᵀ, h]
        Qbar = Q + B_t @ Hinv[:, :n]  # Eq. 8.18
        ahat = a_t + B_t @ Hinv[:, n]  # â = a + B Ĥ⁻¹ h
        # Controller, Eqs. 8.25–8.26: V* = (I + V̄Q)⁻¹ V̄ and w* = V* V̄⁻¹ v̄ = (I + V̄Q)⁻¹ v̄.
        G = jnp.linalg.solve(eye + Vbar @ Q, jnp.concatenate([Vbar, vbar[:, None]], axis=1))
        Vstar, wstar = _sym(G[:, :n]), G[:, n]
        BtV = B_t.T @ Vstar  # (m, n)
        M = _sym(BtV @ B_t + H_t)
        rhs = jnp.concatenate([(B_t.T @ wstar - BtV @ a_t + h_t)[:, None], -BtV @ A_t, BtV], axis=1)
        sol = jnp.linalg.solve(M, rhs)
        o_t, O_t, MinvBtV = sol[:, 0], sol[:, 1 : n + 1], sol[:, n + 1 :]
        # Backward message, Eqs. 8.22–8.24, through the Woodbury identity with the controller's M:
        # (Q̄ + V̄⁻¹)⁻¹ = (V*⁻¹ + B Ĥ⁻¹ Bᵀ)⁻¹ = V* − V*B M⁻¹ BᵀV* =: W, and
        # (Q̄ + V̄⁻¹)⁻¹ V̄⁻¹ v̄ = (I − V*B M⁻¹ Bᵀ) w*. Only the m × m matrix M is inverted (the
        # Riccati form): the n × n forms (I + V̄Q̄)⁻¹ lose float32 precision when Ĥ is small.
        W = _sym(Vstar - BtV.T @ MinvBtV)
        msg = wstar - MinvBtV.T @ (B_t.T @ wstar) - W @ ahat
        V_t = _sym(A_t.T @ W @ A_t)
        v_t = A_t.T @ msg
        return (V_t, v_t), (o_t, O_t, Qbar, ahat, V_t, v_t)

    zeros = (jnp.zeros((n, n), A.dtype), jnp.zeros((n,), A.dtype))  # V_T = 0, v_T = 0
    _, (o, O, Qbar, ahat, V, v) = jax.lax.scan(step, zeros, (A, B, a, H, h, R[1:], r[1:]), reverse=True)
    V = jnp.concatenate([V, zeros[0][None]], axis=0)
    v = jnp.concatenate([v, zeros[1][None]], axis=0)
    return o, O, Qbar, ahat, V, v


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


def _rollout(config: Config, dynamics: Dynamics, A, B, a, offsets, gains, x0):
    def step(x, inputs):
        A_t, B_t, a_t, o_t, O_t = inputs
        u = o_t + O_t @ x
        x_next = A_t @ x + a_t + B_t @ u if config.rollout == "linearized" else dynamics(x, u)
        return x_next, (x_next, u)

    _, (xs, us) = jax.lax.scan(step, x0, (A, B, a, offsets, gains))
    return jnp.concatenate([x0[None], xs], axis=0), us


# ---------------------------------------------------------------------------------------
# The solver


def _check(x0, states, controls):
    if x0.ndim != 1:
        raise ValueError(f"x0 has shape {x0.shape}; expected (n,)")
    n = x0.shape[0]
    if controls.ndim != 2 or controls.shape[0] < 1:
        raise ValueError(f"controls has shape {controls.shape}; expected (T, m) with T ≥ 1")
    if states.shape != (controls.shape[0] + 1, n):
        raise ValueError(f"states has shape {states.shape}; expected (T + 1, n) = {(controls.shape[0] + 1, n)}")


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
    x0, states, controls = jnp.asarray(x0), jnp.asarray(states), jnp.asarray(controls)
    _check(x0, states, controls)
    if params.planning_noise.shape != x0.shape:
        raise ValueError(f"params.planning_noise has shape {params.planning_noise.shape}; expected {x0.shape}")
    n_steps, (n, m) = controls.shape[0], (x0.shape[0], controls.shape[1])
    dtype = x0.dtype
    states = states.at[0].set(x0)

    def iterate(xs, us):
        A, B, a = _linearize(dynamics, xs, us) if linearization is None else linearization(xs[:-1], us)
        R, r, H, h = _expand_cost(cost, xs, us, limits)
        o, O, Qbar, ahat, V, v = _backward(A, B, a, R, r, H, h, params.planning_noise)
        return (A, B, a, R, r, Qbar, ahat, V, v), o, O

    def cond(carry):
        k, done = carry[0], carry[1]
        return (k < config.max_iterations) & ~done

    def body(carry):
        k, _, converged, nonfinite, accepted, scale, xs, us, oh, Oh, L_prev, history = carry
        (A, B, a, *_), o, O = iterate(xs, us)
        eta = jnp.where(accepted, params.damping, 1.0) * scale
        oh_new, Oh_new = (1 - eta) * oh + eta * o, (1 - eta) * Oh + eta * O
        xs_new, us_new = _rollout(config, dynamics, A, B, a, oh_new, Oh_new, x0)
        L = intrinsic_cost(cost, xs_new, us_new, limits)
        finite = jnp.isfinite(L) & jnp.all(jnp.isfinite(xs_new)) & jnp.all(jnp.isfinite(Oh_new))
        finite = finite & jnp.all(jnp.isfinite(oh_new))
        conv = accepted & finite & (jnp.abs(L - L_prev) <= params.tolerance * jnp.maximum(jnp.abs(L), 1e-30))
        # A non-finite iterate is rejected and the step η halved (the solve stops after ten rejections).
        scale = jnp.where(finite, scale, 0.5 * scale)
        exhausted = scale < 2.0**-10
        keep = lambda new, old: jnp.where(finite, new, old)  # noqa: E731
        history = history.at[k].set(jnp.where(finite, L, jnp.nan))
        return (
            k + 1,
            conv | exhausted,
            converged | conv,
            nonfinite | ~finite,
            accepted | finite,
            scale,
            keep(xs_new, xs),
            keep(us_new, us),
            keep(oh_new, oh),
            keep(Oh_new, Oh),
            keep(L, L_prev),
            history,
        )

    carry0 = (
        jnp.zeros((), jnp.int32),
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
    k, _, converged, nonfinite, _, _, xs, us, oh, Oh, L, history = jax.lax.while_loop(cond, body, carry0)
    if config.belief:
        (A, _, _, R, r, Qbar, ahat, V, v), _, _ = iterate(xs, us)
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
        belief_mean=mean,
        belief_cov=cov,
    )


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
