"""C² cubic splines through via-points: a temporal movement primitive (thesis Ch. 5, "Splines").

The trajectory is given by m via-points, times t_0 < t_1 < … < t_{m−1} and control points
g_0 … g_{m−1} ∈ ℝᴰ; on each interval [t_i, t_{i+1}] it is the cubic that interpolates g_i and
g_{i+1}, with continuous first and second derivatives (C²). The policy parameters w are the
via-points; usually the first (the initial state) and sometimes the last (the goal) are fixed
as prior knowledge (:func:`spline_from_parameters`).

Notation (per dimension d = 1 … D, which are independent):
  h_i      t_{i+1} − t_i > 0,  i = 0 … m−2
  Δ_i      (g_{i+1} − g_i) / h_i, the chord slope
  σ_i      s''(t_i), the moments (second derivatives at the knots), i = 0 … m−1
  a, b     on [t_i, t_{i+1}]: a = (t_{i+1} − t)/h_i, b = 1 − a = (t − t_i)/h_i
  v_0, v_e the clamped end velocities s'(t_0), s'(t_{m−1})

Piecewise form (Press et al., Numerical Recipes, §3.3; de Boor 1978, Ch. IV):

  s(t)   = a g_i + b g_{i+1} + ((a³ − a) σ_i + (b³ − b) σ_{i+1}) h_i² / 6          (S1)
  s'(t)  = Δ_i + ((3b² − 1) σ_{i+1} − (3a² − 1) σ_i) h_i / 6                       (S2)
  s''(t) = a σ_i + b σ_{i+1}                                                         (S3)

Continuity of s' at the interior knots gives, for i = 1 … m−2, the tridiagonal system

  h_{i−1} σ_{i−1} + 2 (h_{i−1} + h_i) σ_i + h_i σ_{i+1} = 6 (Δ_i − Δ_{i−1})               (S4)

closed by the boundary conditions

  natural:  σ_0 = 0,  σ_{m−1} = 0                                                     (S5)
  clamped:  2 h_0 σ_0 + h_0 σ_1 = 6 (Δ_0 − v_0),
            h_{m−2} σ_{m−2} + 2 h_{m−2} σ_{m−1} = 6 (v_e − Δ_{m−2})                     (S6)

The matrix is strictly diagonally dominant, so the system is solved without pivoting by
``jax.lax.linalg.tridiagonal_solve`` (all D right-hand sides at once); it is differentiable
with respect to the via-points (and the knot times).

Chosen (the texts are silent):

* Natural boundary conditions by default; ``boundary="clamped"`` takes end velocities, which
  default to zero (start and stop at rest) when not given. For m = 2 a natural spline is the
  straight line, a clamped one the cubic Hermite segment.
* Knot times must be strictly increasing (the thesis writes t_0 ≤ t_1 ≤ …; a repeated knot
  would make h_i = 0). Whether the times are learnable is not stated; here they are arrays
  like the via-points, so they may be traced and differentiated, but
  :func:`spline_from_parameters` treats only the via-points as parameters.
* Outside [t_0, t_{m−1}] the first and last cubic pieces are extrapolated (as
  ``scipy.interpolate.CubicSpline`` does by default); clip t to hold the end point instead.
* Flat parameters (:func:`spline_from_parameters`) are the free via-points in time order,
  each a block of D values: θ = [g_1, …, g_{m−1}] (fixed start) or [g_1, …, g_{m−2}] (fixed
  start and goal), shape ((m − 1)·D,) or ((m − 2)·D,).

References: G. Neumann, PhD thesis (TU Graz 2012), Ch. 5; J. Z. Kolter, A. Y. Ng (ICRA 2009)
(splines as policy parameters); C. de Boor, A Practical Guide to Splines (1978); W. H. Press
et al., Numerical Recipes, 3rd ed., §3.3.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike, DTypeLike

from mpjax._checks import check_int, concrete
from mpjax._struct import pytree_dataclass

BOUNDARY_CONDITIONS = ("natural", "clamped")


@pytree_dataclass
class CubicSpline:
    """A fitted C² cubic spline (:func:`fit_spline`).

    Attributes:
      knots: (m,) strictly increasing knot times t_i.
      values: (m, D) via-points g_i.
      moments: (m, D) second derivatives σ_i = s''(t_i).
    """

    knots: jax.Array
    values: jax.Array
    moments: jax.Array

    @property
    def n_knots(self) -> int:
        return self.knots.shape[-1]

    @property
    def n_dims(self) -> int:
        return self.values.shape[-1]


# ---------------------------------------------------------------------------------------
# Checks (trace time)


def _check_knots(knots: jax.Array) -> None:
    if knots.ndim != 1:
        raise ValueError(f"knots has shape {knots.shape}; expected (m,) knot times")
    if knots.shape[0] < 2:
        raise ValueError(f"knots has shape {knots.shape}; a spline needs m ≥ 2 knots")
    times = concrete(knots)
    if times is None:  # traced: the values are not known here
        return
    if not np.all(np.diff(times) > 0):
        raise ValueError(f"knots={times.tolist()} must be strictly increasing (t_0 < t_1 < … < t_{{m−1}})")


def _check_boundary(boundary: str, start_velocity: ArrayLike | None, end_velocity: ArrayLike | None) -> None:
    if boundary not in BOUNDARY_CONDITIONS:
        raise ValueError(f"boundary={boundary!r} is not known; allowed: {', '.join(BOUNDARY_CONDITIONS)}")
    if boundary == "natural" and (start_velocity is not None or end_velocity is not None):
        raise ValueError(
            "start_velocity/end_velocity are only used with boundary='clamped'; got boundary='natural' with velocities"
        )


def _velocity(name: str, value: ArrayLike | None, n_dims: int, dtype: DTypeLike) -> jax.Array:
    if value is None:
        return jnp.zeros((n_dims,), dtype)
    value = jnp.asarray(value, dtype)
    if value.shape != (n_dims,):
        raise ValueError(f"{name} has shape {value.shape}; expected ({n_dims},) (one per dimension)")
    return value


# ---------------------------------------------------------------------------------------
# Fitting and evaluation


def fit_spline(
    knots: ArrayLike,
    values: ArrayLike,
    boundary: str = "natural",
    start_velocity: ArrayLike | None = None,
    end_velocity: ArrayLike | None = None,
) -> CubicSpline:
    """The C² cubic spline through (t_i, g_i) (Eqs. S4–S6).

    Args:
      knots: (m,) strictly increasing knot times, m ≥ 2.
      values: (m, D) via-points.
      boundary: ``"natural"`` (s'' = 0 at both ends, default) or ``"clamped"`` (given end
        velocities). Static.
      start_velocity, end_velocity: (D,) end velocities v_0, v_e for ``"clamped"`` (default
        zero); must be ``None`` for ``"natural"``.

    Returns:
      The :class:`CubicSpline`.

    Raises:
      ValueError: m < 2, mismatched shapes, non-increasing knots (when concrete), an unknown
        boundary condition or velocities given with ``"natural"``.
    """
    values, knots = jnp.asarray(values), jnp.asarray(knots)
    dtype = jnp.result_type(values.dtype, knots.dtype)
    if not jnp.issubdtype(dtype, jnp.floating):
        dtype = jnp.result_type(float)
    knots = knots.astype(dtype)
    values = values.astype(dtype)
    _check_knots(knots)
    m = knots.shape[0]
    if values.ndim != 2 or values.shape[0] != m:
        raise ValueError(f"values has shape {values.shape}; expected ({m}, D) for {m} knots")
    _check_boundary(boundary, start_velocity, end_velocity)
    d = values.shape[1]

    h = jnp.diff(knots)  # (m−1,)
    slope = jnp.diff(values, axis=0) / h[:, None]  # Δ_i, (m−1, D)
    zero = jnp.zeros((1,), dtype)
    # Interior rows i = 1 … m−2 (Eq. S4): sub-, main and super-diagonal and right-hand side.
    lower = jnp.concatenate([zero, h[:-1], zero])
    upper = jnp.concatenate([zero, h[1:], zero])
    main_inner = 2.0 * (h[:-1] + h[1:])
    rhs_inner = 6.0 * (slope[1:] - slope[:-1])  # (m−2, D)
    if boundary == "natural":  # Eq. S5: σ_0 = σ_{m−1} = 0
        main = jnp.concatenate([jnp.ones((1,), dtype), main_inner, jnp.ones((1,), dtype)])
        rhs_first = jnp.zeros((1, d), dtype)
        rhs_last = jnp.zeros((1, d), dtype)
    else:  # Eq. S6
        v0 = _velocity("start_velocity", start_velocity, d, dtype)
        ve = _velocity("end_velocity", end_velocity, d, dtype)
        main = jnp.concatenate([2.0 * h[:1], main_inner, 2.0 * h[-1:]])
        upper = upper.at[0].set(h[0])
        lower = lower.at[m - 1].set(h[-1])
        rhs_first = 6.0 * (slope[:1] - v0[None, :])
        rhs_last = 6.0 * (ve[None, :] - slope[-1:])
    rhs = jnp.concatenate([rhs_first, rhs_inner, rhs_last], axis=0)  # (m, D)
    moments = jax.lax.linalg.tridiagonal_solve(lower, main, upper, rhs)
    return CubicSpline(knots=knots, values=values, moments=moments)


def evaluate(spline: CubicSpline, t: ArrayLike) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Position, velocity and acceleration of the spline at times t (Eqs. S1–S3).

    Args:
      spline: a :class:`CubicSpline` with m knots and D dimensions.
      t: times of any shape T (a scalar () for one time); outside [t_0, t_{m−1}] the end
        pieces are extrapolated.

    Returns:
      (s, s', s''), each of shape T + (D,).
    """
    knots, g, sigma = spline.knots, spline.values, spline.moments
    t = jnp.asarray(t, knots.dtype)
    i = jnp.clip(jnp.searchsorted(knots, t, side="right") - 1, 0, knots.shape[0] - 2)
    t0, t1 = knots[i], knots[i + 1]
    h = (t1 - t0)[..., None]
    a = ((t1 - t) / (t1 - t0))[..., None]
    b = 1.0 - a
    g0, g1, s0, s1 = g[i], g[i + 1], sigma[i], sigma[i + 1]
    position = a * g0 + b * g1 + ((a**3 - a) * s0 + (b**3 - b) * s1) * h**2 / 6.0  # Eq. S1
    velocity = (g1 - g0) / h + ((3.0 * b**2 - 1.0) * s1 - (3.0 * a**2 - 1.0) * s0) * h / 6.0  # Eq. S2
    acceleration = a * s0 + b * s1  # Eq. S3
    return position, velocity, acceleration


# ---------------------------------------------------------------------------------------
# Via-points as policy parameters


def n_parameters(n_knots: int, n_dims: int, fix_goal: bool = False) -> int:
    """Size of θ for m knots and D dimensions: (m − 1)·D, or (m − 2)·D with a fixed goal.

    Raises:
      ValueError: if no via-point would be free (m < 2, or m < 3 with ``fix_goal``) or D < 1.
    """
    smallest = 3 if fix_goal else 2
    if isinstance(n_knots, bool) or not isinstance(n_knots, int | np.integer) or n_knots < smallest:
        raise ValueError(f"n_knots={n_knots!r} must be an integer ≥ {smallest} (fix_goal={fix_goal})")
    check_int("n_dims", n_dims, 1)
    return (n_knots - 1 - int(fix_goal)) * n_dims


def spline_from_parameters(
    theta: ArrayLike,
    knots: ArrayLike,
    start: ArrayLike,
    goal: ArrayLike | None = None,
    boundary: str = "natural",
    start_velocity: ArrayLike | None = None,
    end_velocity: ArrayLike | None = None,
) -> CubicSpline:
    """A spline whose free via-points are the flat parameter vector θ (thesis Ch. 5).

    The first via-point g_0 = ``start`` is fixed (the initial state); with ``goal`` given the
    last one, g_{m−1} = ``goal``, is fixed too. θ lists the free via-points in time order.

    Args:
      theta: (P,) with P = (m − 1)·D, or (m − 2)·D when ``goal`` is given.
      knots: (m,) strictly increasing knot times.
      start: (D,) the fixed first via-point.
      goal: ``None`` (the last via-point is free, default) or (D,) the fixed last one.
      boundary, start_velocity, end_velocity: as in :func:`fit_spline`.

    Returns:
      The :class:`CubicSpline` (differentiable with respect to θ).

    Raises:
      ValueError: on shapes that do not match m and D (and everything :func:`fit_spline`
        rejects).
    """
    theta = jnp.asarray(theta)
    start = jnp.asarray(start)
    knots = jnp.asarray(knots)
    if start.ndim != 1:
        raise ValueError(f"start has shape {start.shape}; expected (D,)")
    if knots.ndim != 1:
        raise ValueError(f"knots has shape {knots.shape}; expected (m,) knot times")
    d, m = start.shape[0], knots.shape[0]
    size = n_parameters(m, d, fix_goal=goal is not None)
    if theta.shape != (size,):
        fixed = "start and goal" if goal is not None else "start"
        raise ValueError(f"theta has shape {theta.shape}; expected ({size},) for {m} knots, D={d}, fixed {fixed}")
    dtype = jnp.result_type(theta, start)
    rows = [start.astype(dtype)[None, :], theta.astype(dtype).reshape(-1, d)]
    if goal is not None:
        goal = jnp.asarray(goal, dtype)
        if goal.shape != (d,):
            raise ValueError(f"goal has shape {goal.shape}; expected ({d},) like start")
        rows.append(goal[None, :])
    return fit_spline(knots, jnp.concatenate(rows, axis=0), boundary, start_velocity, end_velocity)


def parameters_from_values(values: ArrayLike, fix_goal: bool = False) -> jax.Array:
    """θ of :func:`spline_from_parameters` for via-points ``values`` (m, D) -> (P,)."""
    values = jnp.asarray(values)
    if values.ndim != 2:
        raise ValueError(f"values has shape {values.shape}; expected (m, D)")
    n_parameters(values.shape[0], values.shape[1], fix_goal)
    free = values[1:-1] if fix_goal else values[1:]
    return free.reshape(-1)
