"""Discrete dynamic movement primitives (DMPs): three formulations, three solvers, imitation.

Notation (per degree of freedom d = 1 … D; K basis functions; constants are scalars shared
by all DoFs):

  y, ẏ, ÿ     desired position, velocity, acceleration;  z = τ ẏ (internal state)
  x           phase, τ ẋ = −α_x x, x(0) = 1  →  x(t) = exp(−α_x t / τ) (used in closed form)
  g, y₀       goal and start;  τ > 0 temporal scaling;  a amplitude (grasping form only)
  ψ_i(x)      exp(−h_i (x − c_i)²), i = 1 … K
  f(x)        x Σ_i ψ_i(x) w_i / Σ_i ψ_i(x)      (thesis Ch. 5 / Ch. 8 appendix forcing term)

Transformation systems, all of the form τ ż = α_z(β_z(g − y) − z) + h(x), τ ẏ = z:

* ``"schaal"``    (thesis Ch. 5, Schaal et al. 2003):   h = f(x)
* ``"pastor"``    (thesis Ch. 8 appendix, Pastor et al. 2009):
                  τ ż = α_zβ_z(g − y) − α_z z − α_zβ_z(g − y₀) x + f   →   h = f − α_zβ_z(g − y₀) x
* ``"amplitude"`` (Kroemer et al. 2010, Eq. 3):  τ² ÿ = α_z(β_z(g − y) − τ ẏ) + a f(x)  →  h = a f

An optional coupling term c (an acceleration, m/s² or rad/s²) is added to ÿ, i.e. to h as τ² c
(reactive controllers, detractor fields).

Linear-Gaussian policy view (thesis Ch. 5): ÿ = Φ(x) w + k with Φ(x) = a ψ(x) x / (τ² Σψ)
and k = (α_z(β_z(g − y) − z) + h − a f) / τ² (:func:`features`).

Given the phase, the transformation system is linear with constant coefficients:

  d/dt s = (1/τ) F s + (1/τ) e₂ u(t),   s = [y, z],   F = [[0, 1], [−α_zβ_z, −α_z]],
  u(t) = α_zβ_z g + h(x(t)) + τ² c(t).

Solvers (``Config.solver``), all over the time grid t_n = n Δt, n = 0 … N:

* ``"scan"``: ``lax.scan`` over the steps with ``integrator`` = ``"exact"`` (exact
  discretisation A = exp(F Δt/τ), Γ = ∫₀^Δt exp(F σ/τ) dσ e₂/τ, with u held at its value at
  the step midpoint: s_{n+1} = A s_n + Γ u(t_n + Δt/2); stable for any Δt, second order in the
  forcing), ``"euler"`` (semi-implicit Euler, the movement_primitives scheme) or ``"rk4"``.
* ``"parallel"``: the same exact discretisation solved in O(log N) depth with
  ``lax.associative_scan`` over the affine maps s ↦ A s + Γ u_n (the GPU path when τ differs
  per trajectory).
* ``"linear"``: closed form. The trajectory is linear in θ = [y₀, z₀, α_zβ_z g, a w, −α_zβ_z(g − y₀)]:
  s_n = B_n(τ) θ, with the response basis B(τ) ∈ ℝ^{(N+1)×2×(K+4)} computed once per τ by an
  associative scan. With a τ shared by a batch the whole batch is one linear map: stacking θ of
  every trajectory and DoF as the rows of Θ ∈ ℝ^{(B·D)×(K+4)}, the positions are the GEMM
  Θ Y(τ) and the velocities Θ V(τ), with the output basis [Y, V] ∈ ℝ^{2×(K+4)×(N+1)}
  (:func:`linear_basis`: B(τ)'s rows, ẏ = z/τ folded into V), written as (B, D, N+1) without a
  transpose (:func:`rollout_batch` with ``layout="bdt"``, optionally with the basis computed
  once per τ by the caller): the GPU fast path, a pass over the output at memory bandwidth.

All three agree to float rounding for ``integrator="exact"`` (tests: 1e-5 relative in float32).

Basis functions (**chosen**: the texts fix no centres or widths): ``centers="time"`` puts c_i at
the phase of equally spaced times, c_i = x_end^{(i−1)/(K−1)} (Ijspeert et al. 2013, the
grasping spec's proposal, movement_primitives); ``centers="phase"`` spaces them equally in x ∈
[x_end, 1] (the thesis' "equally spaced in the range of x"). Widths h_i = −ln(overlap)/(c_{i+1} − c_i)²
(the last copies its neighbour), so neighbouring basis functions cross at ``overlap`` (default 0.8,
movement_primitives' value; the Ch. 8 baseline :mod:`mpjax.planning.dmp_baseline` passes 0.5).

Time grid. The last centre x_end is reached at t_end = τ ln(1/x_end)/α_x (:func:`movement_end`;
t_end = τ for the default α_x = −ln 0.01, x_end = 0.01, so τ is the movement's duration). A
grid that ends earlier, N Δt < t_end, would cut the movement silently, so :func:`check_params`
(hence :func:`make_params`, :func:`rollout`, :func:`rollout_batch`) raises for it when τ is
concrete (:func:`check_grid`; half a step of slack). Choose N ≥ τ/Δt with the default constants,
or set ``phase_end`` for the grid (the Ch. 8 baseline uses x_end = exp(−α_x N Δt / τ)).

Constants (:class:`Preset`). A text fixes a DMP by its formulation, α_z, β_z, α_x, K and a
nominal τ; a :class:`Preset` holds them and :meth:`Preset.config` builds the :class:`Config` (τ
is a :class:`Params` field, so it stays on the preset). The library holds the textbook
constants only: :data:`SCHAAL` (α_z = 25, β_z = α_z/4, α_x = −ln 0.01, K = 10, τ = 1; the Ch. 5
text gives no constants; also :class:`Config`'s defaults). The constants a text fixes for one
task (thesis Table 8.2 via-point and Table 8.5 balance-4link, Pastor form; the grasping spec's
amplitude DMP) live with the tasks (``tasks/dmp_presets.py``) and are passed in.

Imitation (:func:`imitate`): g = y(T), y₀ = y(0), ẏ and ÿ by central differences, the target
f_n = (τ² ÿ_n − α_z(β_z(g − y_n) − τ ẏ_n) − (h − a f)(x_n)) / a, then global ridge regression on
the normalised features, w = (ΦᵀΦ + λI)⁻¹ Φᵀ f (``method="ridge"``, the default, as
movement_primitives), or per-basis locally weighted regression (Schaal et al. 2003; Kroemer et
al. 2010 §3.2) w_i = Σ ψ_i x f / Σ ψ_i x² (``"lwr"``). Ridge is the default because LWR treats the
basis functions as if they did not overlap: imitating a 1 s minimum-jerk demo (D = 2, K = 20,
overlap 0.8; measured) it reproduces the demo to 23 % of its span where ridge reaches 0.06 %
(K = 10: 42 % against 0.13 %).

movement_primitives (A. Fabisch, ``movement_primitives.dmp.DMP``; the reference tests
reproduce its open-loop rollouts to float64 rounding). Its

  DMP(n_dims, execution_time, dt, n_weights_per_dim, int_dt=dt, smooth_scaling, alpha_y, beta_y)

is :class:`Config` (n_dims=n_dims, n_basis=n_weights_per_dim, dt=dt, n_steps=len(T) − 1 with
its T = arange(0, execution_time + dt, dt), i.e. execution_time/dt, formulation="pastor" if
smooth_scaling else "schaal", alpha_z=alpha_y, beta_z=beta_y, integrator= its ``step_function``
"euler" or "rk4", phase_lead=1) with :class:`Params` (tau=execution_time, y0=start_y,
goal=goal_y, yd0=start_yd, weights=its weights reshaped (n_dims, n_weights_per_dim)). The
remaining constants are our defaults: alpha_x = −ln 0.01 (its canonical_system_alpha(0.01, …)),
centers="time", phase_end=0.01, overlap=0.8, and y(0) included in the output (its Y[0]).
``phase_lead=1`` is needed because its steppers evaluate the forcing term (and the smooth-scaling
term) at the phase of the *end* of each step, one step ahead of the state; ``phase_lead=0`` (our
default) evaluates it where the equations put it: at the state's time (Euler), the stages' times
(RK4) or the step midpoint (``"exact"``). Not covered: goal_yd/goal_ydd ≠ 0, int_dt < dt, coupling terms
on the velocity, and its np.gradient derivatives in ``imitate`` (ours are second-order one-sided
at the ends).

References: G. Neumann, PhD thesis (TU Graz 2012), Ch. 5 and Ch. 8 appendix; S. Schaal,
J. Peters, J. Nakanishi, A. Ijspeert (2003); P. Pastor et al. (ICRA 2009); A. Ijspeert et al.
(Neural Computation 2013); O. Kroemer et al. (RAS 2010), Eq. 3.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike, DTypeLike

from mpjax._checks import check_choice, check_finite, check_int, real_array, real_scalar_or_array
from mpjax._struct import config_dataclass, field_names, pytree_dataclass
from mpjax.params import Layout, layout, ravel

FORMULATIONS = ("schaal", "pastor", "amplitude")
SOLVERS = ("scan", "parallel", "linear")
MAX_STIFFNESS = 2.5e4  # the largest α_z Δt/τ accepted (:func:`_check_tau`)
LAYOUTS = ("btd", "bdt")
INTEGRATORS = ("exact", "euler", "rk4")
CENTERS = ("time", "phase")
IMITATION_METHODS = ("lwr", "ridge")


def _check_positive_numbers(owner: str, obj: Any, names: tuple[str, ...]) -> None:
    for name in names:
        value = getattr(obj, name)
        if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
            raise ValueError(f"{owner}.{name}={value!r} must be a positive finite number")


@config_dataclass
class Config:
    """Static description of a DMP (sizes, constants, time grid, solver).

    Attributes:
      n_dims: D, number of degrees of freedom (one transformation system each).
      n_basis: K, Gaussian basis functions per DoF (≥ 2).
      formulation: ``"schaal"``, ``"pastor"`` or ``"amplitude"`` (module docstring).
      alpha_z, beta_z: transformation-system constants.
      alpha_x: canonical-system constant (α_s of the Pastor form).
      dt: time step Δt of the output grid, seconds.
      n_steps: N; a rollout returns N + 1 samples t_n = n Δt including the start.
      centers: ``"time"`` or ``"phase"`` placement of the basis centres.
      phase_end: x_end, the phase of the last centre (0 < x_end < 1).
      overlap: value of a basis function at its neighbour's centre (0 < overlap < 1; default
        0.8, movement_primitives' value).
      integrator: ``"exact"``, ``"euler"`` or ``"rk4"`` (``"scan"`` solver only for the last two).
      solver: ``"scan"``, ``"parallel"`` or ``"linear"``.
      phase_lead: L ≥ 0, steps by which the phase of the forcing (and Pastor) term runs ahead of
        the state: at state time t the transformation system sees x(t + L Δt)
        (:func:`forcing_phase`). 0 (default): the phase of the state's own time, as the
        equations read; 1: movement_primitives' Euler and RK4 steppers, which evaluate the
        forcing term at the end of each step (module docstring, "movement_primitives").
    """

    n_dims: int
    n_basis: int
    formulation: str = "schaal"
    alpha_z: float = 25.0
    beta_z: float = 6.25
    alpha_x: float = -math.log(0.01)
    dt: float = 0.01
    n_steps: int = 100
    centers: str = "time"
    phase_end: float = 0.01
    overlap: float = 0.8
    integrator: str = "exact"
    solver: str = "scan"
    phase_lead: int = 0

    def __post_init__(self) -> None:
        check_int("dmp.Config.n_dims", self.n_dims, 1)
        check_int("dmp.Config.n_basis", self.n_basis, 2)
        check_int("dmp.Config.n_steps", self.n_steps, 1)
        check_int("dmp.Config.phase_lead", self.phase_lead, 0)
        check_choice("dmp.Config.formulation", self.formulation, FORMULATIONS)
        check_choice("dmp.Config.solver", self.solver, SOLVERS)
        check_choice("dmp.Config.integrator", self.integrator, INTEGRATORS)
        check_choice("dmp.Config.centers", self.centers, CENTERS)
        _check_positive_numbers("dmp.Config", self, ("alpha_z", "beta_z", "alpha_x", "dt"))
        for name in ("phase_end", "overlap"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and 0.0 < value < 1.0):
                raise ValueError(f"dmp.Config.{name}={value!r} must lie in the open interval (0, 1)")
        if self.solver != "scan" and self.integrator != "exact":
            raise ValueError(
                f"dmp.Config.integrator={self.integrator!r} needs solver='scan'; "
                f"solver={self.solver!r} uses the exact discretisation (integrator='exact')"
            )


@pytree_dataclass
class Params:
    """What one may learn, sweep, vmap or differentiate.

    Attributes:
      weights: (D, K) forcing-term weights w.
      y0: (D,) start position.
      goal: (D,) goal g.
      tau: () temporal scaling τ > 0 (the execution time for the ``"time"``-type phase).
      amplitude: (D,) amplitude a (used by the ``"amplitude"`` formulation only).
      yd0: (D,) start velocity ẏ(0).
    """

    weights: jax.Array
    y0: jax.Array
    goal: jax.Array
    tau: jax.Array
    amplitude: jax.Array
    yd0: jax.Array


@pytree_dataclass
class State:
    """State of one DMP while it is stepped (:func:`step`).

    Attributes:
      y: (D,) position; z: (D,) internal velocity τ ẏ; t: () time since the start, seconds.
    """

    y: jax.Array
    z: jax.Array
    t: jax.Array


@pytree_dataclass
class DMPTrajectory:
    """A rollout on the grid t_n = n Δt, n = 0 … N (batched: a leading episode axis).

    Attributes:
      y: (N + 1, D) positions; yd: (N + 1, D) velocities (batched: (B, N + 1, D), or
        (B, D, N + 1) from :func:`rollout_batch` with ``layout="bdt"``).
    """

    y: jax.Array
    yd: jax.Array


@config_dataclass
class Preset:
    """The constants a text fixes for one DMP, and its nominal τ (module docstring, "Constants").

    Attributes:
      formulation, alpha_z, beta_z, alpha_x, n_basis: as :class:`Config`.
      tau: nominal temporal scaling τ > 0, seconds (a :class:`Params` field, not a :class:`Config` one).
    """

    formulation: str = "schaal"
    alpha_z: float = 25.0
    beta_z: float = 6.25
    alpha_x: float = -math.log(0.01)
    n_basis: int = 10
    tau: float = 1.0

    def __post_init__(self) -> None:
        check_choice("dmp.Preset.formulation", self.formulation, FORMULATIONS)
        check_int("dmp.Preset.n_basis", self.n_basis, 2)
        _check_positive_numbers("dmp.Preset", self, ("alpha_z", "beta_z", "alpha_x", "tau"))

    def config(self, n_dims: int, **overrides: Any) -> Config:
        """The :class:`Config` of these constants for D = ``n_dims`` DoFs.

        Args:
          n_dims: D.
          **overrides: further :class:`Config` fields (``dt``, ``n_steps``, ``phase_end``, ...), or
            replacements of the preset's own (``n_basis``, ...).

        Raises:
          ValueError: an override that is not a :class:`Config` field (τ: ``preset.replace(tau=...)``).
        """
        allowed = set(field_names(Config)) - {"n_dims"}
        unknown = sorted(set(overrides) - allowed)
        if unknown:
            hint = "; tau is a Params field: use preset.replace(tau=...)" if "tau" in unknown else ""
            raise ValueError(
                f"dmp.Preset.config overrides {unknown} are not dmp.Config fields; allowed: "
                f"{', '.join(sorted(allowed))}{hint}"
            )
        constants = {name: getattr(self, name) for name in ("formulation", "alpha_z", "beta_z", "alpha_x", "n_basis")}
        return Config(n_dims=n_dims, **(constants | overrides))


SCHAAL = Preset()
"""Schaal et al. (2003) / Ijspeert et al. (2013): α_z = 25, β_z = α_z/4, α_x = −ln 0.01, K = 10, τ = 1."""


def default_params(config: Config, *, tau: ArrayLike = 1.0, dtype: DTypeLike | None = None) -> Params:
    """Zero weights, start 0, goal 1, unit amplitude, zero start velocity.

    dtype: float dtype of every field; default: JAX's default float, float64 under
    ``jax_enable_x64`` (resolved at call time).
    """
    d, k = config.n_dims, config.n_basis
    dtype = jnp.result_type(float) if dtype is None else dtype
    return Params(
        weights=jnp.zeros((d, k), dtype),
        y0=jnp.zeros((d,), dtype),
        goal=jnp.ones((d,), dtype),
        tau=jnp.asarray(tau, dtype),
        amplitude=jnp.ones((d,), dtype),
        yd0=jnp.zeros((d,), dtype),
    )


def make_params(
    config: Config,
    weights: ArrayLike,
    y0: ArrayLike | None,
    goal: ArrayLike | None,
    tau: ArrayLike = 1.0,
    amplitude: ArrayLike | None = None,
    yd0: ArrayLike | None = None,
) -> Params:
    """Build validated :class:`Params` (broadcasting scalars to (D,)).

    The dtype is that of ``weights`` if floating, else JAX's default float (float64 under
    ``jax_enable_x64``).

    Raises:
      ValueError: mismatched shapes or a non-positive ``tau`` (when concrete).
    """
    d = config.n_dims
    weights = real_array("weights", weights)
    check_finite("weights", weights)
    dtype = weights.dtype if jnp.issubdtype(weights.dtype, jnp.floating) else jnp.result_type(float)

    def vec(name: str, value: ArrayLike | None, default: float) -> jax.Array:
        value = real_scalar_or_array(name, default if value is None else value, dtype)
        check_finite(name, value)
        if value.ndim == 0:
            value = jnp.full((d,), value, dtype)
        if value.shape != (d,):
            raise ValueError(f"{name} has shape {value.shape}; expected ({d},) for n_dims={d}")
        return value

    tau = real_scalar_or_array("tau", tau, dtype)
    params = Params(
        weights=weights.astype(dtype),
        y0=vec("y0", y0, 0.0),
        goal=vec("goal", goal, 1.0),
        tau=jnp.asarray(tau, dtype),
        amplitude=vec("amplitude", amplitude, 1.0),
        yd0=vec("yd0", yd0, 0.0),
    )
    check_params(config, params)
    return params


def check_params(config: Config, params: Params, batched: bool = False) -> None:
    """Raise ``ValueError`` for shapes that do not match ``config`` or a concrete τ ≤ 0.

    Args:
      batched: allow one leading batch axis on every field (then τ may be () or (B,)).
    """
    d, k = config.n_dims, config.n_basis
    lead = 1 if batched else 0
    expected = {"weights": (d, k), "y0": (d,), "goal": (d,), "amplitude": (d,), "yd0": (d,), "tau": ()}
    for name, shape in expected.items():
        value = getattr(params, name)
        got = tuple(np.shape(value))
        if got[len(got) - len(shape) :] != shape or len(got) - len(shape) > lead or len(got) < len(shape):
            raise ValueError(
                f"dmp.Params.{name} has shape {got}; expected {shape}"
                + (" with an optional leading batch axis" if batched else "")
                + f" for n_dims={d}, n_basis={k}"
            )
    _check_tau(config, params.tau, "dmp.Params.tau")


def _check_tau(config: Config, tau: ArrayLike, name: str) -> None:
    """τ > 0 and finite, and a grid that covers the movement (:func:`check_grid`), when concrete."""
    if not isinstance(tau, jax.core.Tracer):
        tau = np.asarray(tau)
        if not np.all(np.isfinite(tau)) or np.any(tau <= 0):
            raise ValueError(f"{name}={tau!r} must be positive and finite")
        # the step's exponential exp(F Δt/τ) (:func:`discretize`) is NaN in float32 once
        # α_z Δt/τ passes ~8·10⁴ (measured: 2.5·10⁴ fine); such a τ ends the movement within a
        # thousandth of one time step, so it is refused rather than rolled out as NaN
        tau_min = config.alpha_z * config.dt / MAX_STIFFNESS
        if np.any(tau < tau_min * (1 - 1e-6)):  # float32 τ = 1e-5 is 9.99999997e-6
            raise ValueError(
                f"{name}={float(np.min(tau))!r} is below α_z·dt/{MAX_STIFFNESS:g} = {tau_min:.3g} s: the movement "
                f"would end within a fraction of one time step dt={config.dt}; allowed: tau ≥ {tau_min:.3g}"
            )
        check_grid(config, float(np.max(tau)))


def movement_end(config: Config, tau: float) -> float:
    """t_end = τ ln(1/x_end) / α_x (s): when the phase reaches the last basis centre x_end.

    With the default constants (α_x = −ln 0.01, x_end = 0.01) t_end = τ: τ is the movement's
    duration, as in movement_primitives (``execution_time``).
    """
    return float(tau) * math.log(1.0 / config.phase_end) / config.alpha_x


def check_grid(config: Config, tau: float) -> None:
    """``ValueError`` when the time grid N Δt ends before :func:`movement_end` (to half a step).

    A shorter grid would silently cut the movement: the last basis functions never act and
    y_N is not the end of the movement. (With the default constants the rule is N ≥ τ/Δt.)
    """
    n, dt = config.n_steps, config.dt
    t_end = movement_end(config, tau)
    if n * dt < t_end - 0.5 * dt:  # half a step of slack absorbs the rounding of τ/Δt
        need = math.ceil(t_end / dt - 0.5)
        raise ValueError(
            f"dmp.Config.n_steps={n} with dt={dt} covers {n * dt:.6g} s, but with tau={tau:.6g}, alpha_x="
            f"{config.alpha_x:.6g} and phase_end={config.phase_end:.6g} the phase reaches the last basis centre "
            f"only at t = tau·ln(1/phase_end)/alpha_x = {t_end:.6g} s: the rollout would stop before the movement "
            f"ends. Use n_steps ≥ {need} (tau/dt for the default alpha_x and phase_end), a smaller tau or a larger "
            "phase_end"
        )


# ---------------------------------------------------------------------------------------------
# Phase, basis functions, forcing term


def basis_centers_widths(config: Config, dtype: DTypeLike | None = None) -> tuple[jax.Array, jax.Array]:
    """Centres c (K,) and widths h (K,) of the Gaussian basis functions (module docstring).

    dtype: default: JAX's default float, float64 under ``jax_enable_x64``.
    """
    dtype = jnp.result_type(float) if dtype is None else dtype
    k = config.n_basis
    i = np.arange(k) / (k - 1)
    c = config.phase_end**i if config.centers == "time" else 1.0 - (1.0 - config.phase_end) * i
    gaps = np.abs(np.diff(c))
    h = -math.log(config.overlap) / gaps**2
    h = np.concatenate([h, h[-1:]])
    return jnp.asarray(c, dtype), jnp.asarray(h, dtype)


def phase(config: Config, tau: ArrayLike, t: ArrayLike) -> jax.Array:
    """Phase x(t) = exp(−α_x t / τ). t: any shape → same shape."""
    return jnp.exp(-config.alpha_x * t / tau)


def forcing_phase(config: Config, tau: ArrayLike, t: ArrayLike) -> jax.Array:
    """The phase the forcing (and Pastor) term sees at state time t: x(t + L Δt), L = ``phase_lead``.

    t: any shape → same shape; x(t) itself for the default L = 0.
    """
    if config.phase_lead:
        t = t + config.phase_lead * config.dt
    return phase(config, tau, t)


def normalized_basis(config: Config, x: jax.Array) -> jax.Array:
    """ψ(x) x / Σψ(x): (...,) → (..., K), the regressors of the forcing term (thesis Ch. 5)."""
    c, h = basis_centers_widths(config, x.dtype)
    lead = (1,) * x.ndim
    c, h, x = c.reshape(lead + c.shape), h.reshape(lead + h.shape), x[..., None]
    psi = jnp.exp(-h * (x - c) ** 2)
    return psi * x / jnp.sum(psi, axis=-1, keepdims=True)


def forcing(config: Config, weights: jax.Array, x: jax.Array) -> jax.Array:
    """f(x) = x Σψ w / Σψ per DoF. weights (D, K), x () → (D,)."""
    return weights @ normalized_basis(config, x)


def _pastor(config: Config) -> float:
    return 1.0 if config.formulation == "pastor" else 0.0


def _scale(config: Config, params: Params) -> jax.Array:
    """Multiplier a of f: the amplitude for the grasping form, 1 otherwise. (D,)."""
    if config.formulation == "amplitude":
        return params.amplitude
    return jnp.ones_like(params.amplitude)


def _input(config: Config, params: Params, x: jax.Array, coupling: jax.Array | None = None) -> jax.Array:
    """u = α_zβ_z g + h(x) + τ² c, the input of the linear system. (D,)."""
    ab = config.alpha_z * config.beta_z
    u = ab * params.goal + _scale(config, params) * forcing(config, params.weights, x)
    u = u - _pastor(config) * ab * (params.goal - params.y0) * x
    if coupling is not None:
        u = u + params.tau**2 * coupling
    return u


def acceleration(
    config: Config,
    params: Params,
    y: jax.Array,
    z: jax.Array,
    x: jax.Array,
    coupling: jax.Array | None = None,
) -> jax.Array:
    """ÿ = (α_z(β_z(g − y) − z) + h(x)) / τ² + c. y, z (D,), x () → (D,)."""
    u = _input(config, params, x, coupling)
    return (u - config.alpha_z * config.beta_z * y - config.alpha_z * z) / params.tau**2


def features(config: Config, params: Params, y: jax.Array, z: jax.Array, x: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Linear-Gaussian policy view ÿ = Φ(x) w + k (thesis Ch. 5).

    Args:
      y, z: (D,) position and internal velocity τẏ; x: () phase of the forcing term
        (:func:`forcing_phase` of the state's time).

    Returns:
      (Phi, k): Phi (D, K) with ÿ_d = Phi[d] · w[d] + k[d], and k (D,).
    """
    tau2 = params.tau**2
    phi = normalized_basis(config, x) / tau2
    scale = _scale(config, params)
    big_phi = scale[:, None] * phi[None, :]
    ab = config.alpha_z * config.beta_z
    k = (ab * (params.goal - y) - config.alpha_z * z - _pastor(config) * ab * (params.goal - params.y0) * x) / tau2
    return big_phi, k


# ---------------------------------------------------------------------------------------------
# Exact discretisation


def discretize(config: Config, tau: ArrayLike) -> tuple[jax.Array, jax.Array]:
    """Exact zero-order-hold discretisation of the transformation system over Δt.

    Returns:
      (A, Γ): A (2, 2) = exp(F Δt/τ) and Γ (2,) = ∫₀^Δt exp(F σ/τ) dσ e₂/τ, so that
      s_{n+1} = A s_n + Γ u for an input u held over the step.
    """
    tau = jnp.asarray(tau)
    dtype = tau.dtype
    ab, az = config.alpha_z * config.beta_z, config.alpha_z
    m = jnp.array([[0.0, 1.0, 0.0], [-ab, -az, 1.0], [0.0, 0.0, 0.0]], dtype)
    e = jax.scipy.linalg.expm(m * (config.dt / tau))
    return e[:2, :2], e[:2, 2]


def _affine_compose(first, second):
    """(A₁, b₁) then (A₂, b₂) = (A₂A₁, A₂b₁ + b₂). A (..., 2, 2), b (..., 2, P)."""
    a1, b1 = first
    a2, b2 = second
    return a2 @ a1, a2 @ b1 + b2


def response_basis(config: Config, tau: ArrayLike) -> jax.Array:
    """Closed-form response B(τ) of the exact discretisation: s_n = B_n θ.

    θ = [y₀, z₀, α_zβ_z g, a w₁ … a w_K, −α_zβ_z(g − y₀)] (K + 4 entries per DoF; the last
    only matters for the Pastor form).

    Returns:
      (N + 1, 2, K + 4).
    """
    tau = jnp.asarray(tau)
    a, gamma = discretize(config, tau)
    n = config.n_steps
    x_mid = forcing_phase(config, tau, (jnp.arange(n, dtype=tau.dtype) + 0.5) * config.dt)  # (N,)
    inputs = jnp.concatenate(
        [jnp.ones((n, 1), tau.dtype), normalized_basis(config, x_mid), x_mid[:, None]], axis=1
    )  # (N, K + 2): coefficients of α_zβ_z g, a w_i, −α_zβ_z(g − y₀) in u_n
    b = gamma[None, :, None] * inputs[:, None, :]  # (N, 2, K + 2)
    a_all = jnp.broadcast_to(a, (n, 2, 2))
    a_cum, b_cum = jax.lax.associative_scan(_affine_compose, (a_all, b))
    eye = jnp.eye(2, dtype=tau.dtype)
    a_pow = jnp.concatenate([eye[None], a_cum], axis=0)  # (N + 1, 2, 2): A^n
    forced = jnp.concatenate([jnp.zeros((1, 2, inputs.shape[1]), tau.dtype), b_cum], axis=0)
    return jnp.concatenate([a_pow, forced], axis=2)


def _theta(config: Config, params: Params) -> jax.Array:
    """θ (D, K + 4) of :func:`response_basis`."""
    ab = config.alpha_z * config.beta_z
    scale = _scale(config, params)
    pastor = _pastor(config) * ab * (params.goal - params.y0)
    return jnp.concatenate(
        [
            params.y0[:, None],
            (params.tau * params.yd0)[:, None],
            (ab * params.goal)[:, None],
            scale[:, None] * params.weights,
            -pastor[:, None],
        ],
        axis=1,
    )


def linear_basis(config: Config, tau: ArrayLike) -> jax.Array:
    """The closed form's output basis [Y, V] for one τ: y_n = θ · Y[:, n], ẏ_n = θ · V[:, n].

    Y and V are the position and internal-velocity rows of :func:`response_basis`, transposed,
    with ẏ = z/τ folded into V; θ (K + 4 entries per DoF) as there. The basis depends only on τ
    and the :class:`Config` (basis functions, α_z, β_z, α_x, Δt, N), not on the weights, start
    or goal: compute it once per τ and pass it to :func:`rollout_batch` (``basis=``) for every
    batch that shares that τ.

    Args:
      tau: () one τ > 0 (a per-trajectory τ has one basis per trajectory: :func:`rollout_batch`
        computes those itself).

    Returns:
      (2, K + 4, N + 1): Y = [0], V = [1].

    Raises:
      ValueError: a τ that is not a scalar, or a concrete τ ≤ 0 or longer than the grid.
    """
    if np.ndim(tau) != 0:
        raise ValueError(f"dmp.linear_basis: tau has shape {np.shape(tau)}; expected () (one τ shared by a batch)")
    _check_tau(config, tau, "dmp.linear_basis: tau")
    tau = jnp.asarray(tau)
    basis = response_basis(config, tau)  # (N + 1, 2, K + 4)
    return jnp.stack([basis[:, 0].T, (basis[:, 1] / tau).T])


# Up to this many basis columns the combination B θ of one trajectory in (N + 1, D) order is
# an unrolled sum of broadcasts: one elementwise fusion that writes the trajectory once (under
# vmap a dot_general writes it in its own layout and transposes it afterwards: 1.4x slower for
# B2a on a 2-core CPU; the transposition-free GEMM is rollout_batch's layout="bdt").
_UNROLL_COLUMNS = 64


def combine(basis: jax.Array, theta: jax.Array) -> jax.Array:
    """Σ_p basis[n, p] θ[d, p] for every DoF: basis (N + 1, P), theta (D, P) → (N + 1, D)."""
    p = basis.shape[-1]
    if p > _UNROLL_COLUMNS:
        return basis @ theta.T
    out = basis[:, 0:1] * theta[None, :, 0]
    for j in range(1, p):
        out = out + basis[:, j : j + 1] * theta[None, :, j]
    return out


# ---------------------------------------------------------------------------------------------
# Stepping and rollouts


def initial_state(config: Config, params: Params) -> State:
    """The state at t = 0: y = y₀, z = τ ẏ₀."""
    return State(y=params.y0, z=params.tau * params.yd0, t=jnp.zeros((), params.y0.dtype))


def step(config: Config, params: Params, state: State, coupling: jax.Array | None = None) -> State:
    """Advance one step Δt with ``config.integrator``; the coupling c (D,) is held over the step.

    Args:
      state: current :class:`State`.
      coupling: optional (D,) acceleration added to ÿ (reactive controllers).

    Returns:
      The :class:`State` at t + Δt.
    """
    dt, tau = config.dt, params.tau
    y, z, t = state.y, state.z, state.t
    if config.integrator == "exact":
        a, gamma = discretize(config, tau)
        u = _input(config, params, forcing_phase(config, tau, t + 0.5 * dt), coupling)
        y_new = a[0, 0] * y + a[0, 1] * z + gamma[0] * u
        z_new = a[1, 0] * y + a[1, 1] * z + gamma[1] * u
    elif config.integrator == "euler":  # semi-implicit: velocity first (movement_primitives)
        zdot = tau * acceleration(config, params, y, z, forcing_phase(config, tau, t), coupling)
        z_new = z + dt * zdot
        y_new = y + dt * z_new / tau
    else:  # rk4 on (y, z) with the phase in closed form

        def deriv(yy, zz, tt):
            return zz / tau, tau * acceleration(config, params, yy, zz, forcing_phase(config, tau, tt), coupling)

        k1y, k1z = deriv(y, z, t)
        k2y, k2z = deriv(y + 0.5 * dt * k1y, z + 0.5 * dt * k1z, t + 0.5 * dt)
        k3y, k3z = deriv(y + 0.5 * dt * k2y, z + 0.5 * dt * k2z, t + 0.5 * dt)
        k4y, k4z = deriv(y + dt * k3y, z + dt * k3z, t + dt)
        y_new = y + dt / 6.0 * (k1y + 2.0 * k2y + 2.0 * k3y + k4y)
        z_new = z + dt / 6.0 * (k1z + 2.0 * k2z + 2.0 * k3z + k4z)
    return State(y=y_new, z=z_new, t=t + dt)


def _rollout_scan(config: Config, params: Params) -> tuple[jax.Array, jax.Array]:
    def body(state, _):
        new = step(config, params, state)
        return new, (new.y, new.z)

    state0 = initial_state(config, params)
    _, (ys, zs) = jax.lax.scan(body, state0, None, length=config.n_steps)
    return jnp.concatenate([state0.y[None], ys]), jnp.concatenate([state0.z[None], zs]) / params.tau


def _rollout_parallel(config: Config, params: Params) -> tuple[jax.Array, jax.Array]:
    tau = params.tau
    a, gamma = discretize(config, tau)
    n = config.n_steps
    x_mid = forcing_phase(config, tau, (jnp.arange(n, dtype=tau.dtype) + 0.5) * config.dt)
    u = jax.vmap(lambda x: _input(config, params, x))(x_mid)  # (N, D)
    s0 = jnp.stack([params.y0, tau * params.yd0])  # (2, D)
    b = gamma[None, :, None] * u[:, None, :]  # (N, 2, D)
    b = b.at[0].add(a @ s0)  # fold the initial state into the first map
    a_all = jnp.broadcast_to(a, (n, 2, 2))
    _, s = jax.lax.associative_scan(_affine_compose, (a_all, b))
    s = jnp.concatenate([s0[None], s], axis=0)  # (N + 1, 2, D)
    return s[:, 0], s[:, 1] / tau


def _rollout_linear(config: Config, params: Params, basis: jax.Array | None = None) -> tuple[jax.Array, jax.Array]:
    basis = linear_basis(config, params.tau) if basis is None else basis
    theta = _theta(config, params)
    # one output at a time, ẏ = z/τ folded into the (small) basis: each trajectory array is
    # written exactly once
    return combine(basis[0].T, theta), combine(basis[1].T, theta)


def _gemm_batch(config: Config, params: Params, axes: Params, basis: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Shared-τ closed form of a batch, (B, D, N + 1) each: one GEMM Θ Y, Θ V per output.

    Θ (B·D, K + 4) holds θ of every trajectory and DoF as rows, so each GEMM writes its output
    row after row in the order of the result; one GEMM over [Y V] would write both outputs into
    one array, and splitting it into y and ẏ would copy each once more.
    """
    theta = jax.vmap(lambda p: _theta(config, p), in_axes=(axes,))(params)  # (B, D, K + 4)
    b, d, p = theta.shape
    rows = theta.reshape(b * d, p)
    # HIGHEST: float32 GEMMs on a GPU default to TF32 (10-bit mantissa), which the other
    # solvers and the per-trajectory path do not round to
    y, yd = (jnp.matmul(rows, basis[i], precision=jax.lax.Precision.HIGHEST).reshape(b, d, -1) for i in (0, 1))
    return y, yd


_SOLVERS = {"scan": _rollout_scan, "parallel": _rollout_parallel, "linear": _rollout_linear}


def rollout(config: Config, params: Params) -> DMPTrajectory:
    """The desired trajectory of one DMP on t_n = n Δt, n = 0 … N, with ``config.solver``.

    Args:
      params: single-instance :class:`Params` (weights (D, K)).

    Returns:
      :class:`DMPTrajectory` with y, yd of shape (N + 1, D).
    """
    check_params(config, params)
    y, yd = _SOLVERS[config.solver](config, params)
    return DMPTrajectory(y=y, yd=yd)


def batch_axes(params: Params) -> Params:
    """vmap in_axes for batched params: 0 for fields with a leading batch axis, None otherwise.

    Returns:
      a :class:`Params` whose leaves are axis specs (0 or ``None``), not arrays.
    """
    ranks = {"weights": 2, "y0": 1, "goal": 1, "tau": 0, "amplitude": 1, "yd0": 1}
    axes: dict[str, Any] = {name: (0 if np.ndim(getattr(params, name)) > r else None) for name, r in ranks.items()}
    return Params(**axes)


def rollout_batch(
    config: Config, params: Params, *, layout: str = "btd", basis: jax.Array | None = None
) -> DMPTrajectory:
    """:func:`rollout` of a batch: every field may carry a leading axis B, or be shared.

    A shared τ (shape ()) keeps the solver's τ-dependent work (discretisation, the
    ``"linear"`` response basis) out of the batch: it is computed once per call, or not at all
    when ``basis`` is given.

    Args:
      params: batched :class:`Params` (:func:`batch_axes`).
      layout: ``"btd"`` (default): y, yd of shape (B, N + 1, D), as :func:`rollout`'s per
        trajectory; ``"bdt"``: (B, D, N + 1), time last. With the ``"linear"`` solver and a
        shared τ, ``"bdt"`` is the order in which the closed form's GEMMs Θ Y, Θ V
        (:func:`linear_basis`; Θ (B·D, K + 4)) write their results, so the outputs are written
        once, at memory bandwidth; ``"btd"`` is then one elementwise fusion per output (a GEMM
        would need a transposing pass). Otherwise ``"bdt"`` transposes the (B, N + 1, D) result.
      basis: optional (2, K + 4, N + 1) :func:`linear_basis` of the batch's shared τ, computed
        once by the caller (it must be that τ's: not checked); ``"linear"`` solver and shared τ
        only.

    Returns:
      :class:`DMPTrajectory` with y, yd of shape (B, N + 1, D) (``layout="btd"``) or
      (B, D, N + 1) (``"bdt"``).

    Raises:
      ValueError: params without a batch axis, an unknown ``layout``, or a ``basis`` of another
        shape, solver or with a per-trajectory τ.
    """
    check_params(config, params, batched=True)
    check_choice("dmp.rollout_batch layout", layout, LAYOUTS)
    axes = batch_axes(params)
    if all(a is None for a in jax.tree_util.tree_leaves(axes, is_leaf=lambda v: v is None)):
        raise ValueError("rollout_batch: no field of params has a batch axis; use rollout for one DMP")
    shared_tau = axes.tau is None
    if basis is not None:
        want = (2, config.n_basis + 4, config.n_steps + 1)
        if config.solver != "linear" or not shared_tau or tuple(np.shape(basis)) != want:
            raise ValueError(
                f"dmp.rollout_batch: basis of shape {tuple(np.shape(basis))} with solver={config.solver!r} and tau "
                f"of shape {tuple(np.shape(params.tau))}; a basis needs solver='linear', one shared tau (shape ()) "
                f"and shape {want} (dmp.linear_basis)"
            )
    if config.solver == "linear" and shared_tau:
        basis = linear_basis(config, params.tau) if basis is None else basis
        if layout == "bdt":
            y, yd = _gemm_batch(config, params, axes, basis)
            return DMPTrajectory(y=y, yd=yd)

    def one(p):
        if basis is not None:  # shared: computed once above, outside the vmap
            y, yd = _rollout_linear(config, p, basis)
        else:
            y, yd = _SOLVERS[config.solver](config, p)
        return DMPTrajectory(y=y, yd=yd)

    traj = jax.vmap(one, in_axes=(axes,))(params)
    if layout == "bdt":
        traj = DMPTrajectory(y=jnp.swapaxes(traj.y, 1, 2), yd=jnp.swapaxes(traj.yd, 1, 2))
    return traj


# ---------------------------------------------------------------------------------------------
# Imitation


def _check_demo(config: Config, shape: tuple[int, ...], method: str) -> None:
    if len(shape) != 2 or shape[1] != config.n_dims:
        raise ValueError(f"demo has shape {shape}; expected (T, {config.n_dims}) for n_dims={config.n_dims}")
    if shape[0] < max(4, config.n_basis):
        raise ValueError(
            f"demo has {shape[0]} samples; at least max(4, n_basis={config.n_basis}) are needed to fit "
            f"{config.n_basis} basis functions"
        )
    if method not in IMITATION_METHODS:
        raise ValueError(f"method={method!r} is not known; allowed: {', '.join(IMITATION_METHODS)}")


def finite_differences(y: jax.Array, dt: float) -> tuple[jax.Array, jax.Array]:
    """Velocity and acceleration of samples y (T, D), T ≥ 4, by second-order finite differences.

    Central differences inside, second-order one-sided ones at both ends (a first-order start
    velocity would offset the whole imitated trajectory by O(Δt)).
    """
    if y.shape[0] < 4:
        raise ValueError(f"finite_differences needs at least 4 samples, got {y.shape[0]}")
    inner_v = (y[2:] - y[:-2]) / (2 * dt)
    v0 = (-3 * y[0] + 4 * y[1] - y[2]) / (2 * dt)
    v1 = (3 * y[-1] - 4 * y[-2] + y[-3]) / (2 * dt)
    inner_a = (y[2:] - 2 * y[1:-1] + y[:-2]) / dt**2
    a0 = (2 * y[0] - 5 * y[1] + 4 * y[2] - y[3]) / dt**2
    a1 = (2 * y[-1] - 5 * y[-2] + 4 * y[-3] - y[-4]) / dt**2
    return (
        jnp.concatenate([v0[None], inner_v, v1[None]]),
        jnp.concatenate([a0[None], inner_a, a1[None]]),
    )


def imitate(
    config: Config,
    demo: jax.Array,
    *,
    dt: float | None = None,
    tau: jax.Array | float | None = None,
    method: str = "ridge",
    regularization: float = 1e-8,
    amplitude: jax.Array | float | None = None,
) -> Params:
    """Learn DMP parameters from one demonstrated trajectory.

    Args:
      demo: (T, D) positions sampled every ``dt`` seconds (T ≥ max(4, K)).
      dt: sample spacing; default ``config.dt``.
      tau: τ of the result; default the demo's duration (T − 1) dt.
      method: ``"ridge"`` (default: global ridge regression, as movement_primitives' ``imitate``)
        or ``"lwr"`` (per-basis locally weighted regression, the classic local fit; module
        docstring, "Imitation").
      regularization: λ of the ridge regression (and a floor for the LWR denominators).
      amplitude: (D,) amplitude a; default 1, or |g − y₀| for the ``"amplitude"`` form
        (1 where the demo does not move).

    Returns:
      :class:`Params` with y₀ = demo[0], g = demo[−1], ẏ₀ from the demo.

    For a batch of demos (B, T, D) use :func:`imitate_batch`.
    """
    demo = jnp.asarray(demo)
    _check_demo(config, demo.shape, method)
    n_samples = demo.shape[0]
    dt = config.dt if dt is None else float(dt)
    if not dt > 0:
        raise ValueError(f"dt={dt!r} must be positive")
    if not jnp.issubdtype(demo.dtype, jnp.floating):
        demo = demo.astype(jnp.result_type(float))  # integer demo: JAX's default float
    dtype = demo.dtype
    tau = jnp.asarray((n_samples - 1) * dt if tau is None else tau, dtype)
    if not isinstance(tau, jax.core.Tracer) and not float(tau) > 0:
        raise ValueError(f"tau={float(tau)!r} must be positive")

    y0, goal = demo[0], demo[-1]
    yd, ydd = finite_differences(demo, dt)
    if amplitude is None:
        if config.formulation == "amplitude":
            span = jnp.abs(goal - y0)
            amplitude = jnp.where(span > 1e-8, span, 1.0)
        else:
            amplitude = jnp.ones_like(y0)
    amplitude = jnp.broadcast_to(jnp.asarray(amplitude, dtype), y0.shape)
    params = Params(
        weights=jnp.zeros((config.n_dims, config.n_basis), dtype),
        y0=y0,
        goal=goal,
        tau=tau,
        amplitude=amplitude,
        yd0=yd[0],
    )
    scale = _scale(config, params)

    t = jnp.arange(n_samples, dtype=dtype) * dt
    x = forcing_phase(config, tau, t)  # (T,): the phase the rollout's forcing term sees at t_n
    ab = config.alpha_z * config.beta_z
    h_rest = -_pastor(config) * ab * (goal - y0)[None, :] * x[:, None]  # (T, D): h − a f
    f_target = (tau**2 * ydd - config.alpha_z * (config.beta_z * (goal[None, :] - demo) - tau * yd) - h_rest) / scale[
        None, :
    ]

    if method == "lwr":  # Schaal et al. 2003: w_i = Σ ψ_i x f / Σ ψ_i x²
        c, h = basis_centers_widths(config, dtype)
        psi = jnp.exp(-h[None, :] * (x[:, None] - c[None, :]) ** 2)  # (T, K)
        num = (psi * x[:, None]).T @ f_target  # (K, D)
        den = (psi * x[:, None] ** 2).sum(axis=0)  # (K,)
        weights = (num / jnp.maximum(den, regularization)[:, None]).T
    else:
        phi = normalized_basis(config, x)  # (T, K)
        gram = phi.T @ phi + regularization * jnp.eye(config.n_basis, dtype=dtype)
        weights = jnp.linalg.solve(gram, phi.T @ f_target).T
    return dataclasses.replace(params, weights=weights)


def imitate_batch(config: Config, demos: jax.Array, **kwargs: Any) -> Params:
    """:func:`imitate` for (B, T, D) demonstrations (one compiled call). Returns batched params."""
    demos = jnp.asarray(demos)
    if demos.ndim != 3:
        raise ValueError(f"demos has shape {demos.shape}; expected (B, T, {config.n_dims})")
    _check_demo(config, demos.shape[1:], kwargs.get("method", "ridge"))
    return jax.vmap(lambda d: imitate(config, d, **kwargs))(demos)


# ---------------------------------------------------------------------------------------------
# Flat parameter vectors for policy search (:mod:`mpjax.params` layouts)

VECTOR_FIELDS = ("weights", "y0", "goal", "tau", "amplitude", "yd0")


def _check_fields(fields: Sequence[str]) -> tuple[str, ...]:
    fields = tuple(fields)
    bad = [f for f in fields if f not in VECTOR_FIELDS]
    if bad or not fields or len(set(fields)) != len(fields):
        raise ValueError(f"fields={fields!r}: each must be one of {', '.join(VECTOR_FIELDS)}, without repeats")
    return fields


def vector_size(config: Config, fields: Sequence[str] = ("weights",)) -> int:
    """Length of :func:`to_vector` for ``fields`` (weights: D·K, tau: 1, others: D)."""
    sizes = {"weights": config.n_dims * config.n_basis, "tau": 1}
    return sum(sizes.get(f, config.n_dims) for f in _check_fields(fields))


def fields_layout(template: Params, fields: Sequence[str] = ("weights",)) -> Layout:
    """The :class:`~mpjax.params.Layout` of the chosen fields of ``template`` (in the given order)."""
    return layout(tuple(getattr(template, f) for f in _check_fields(fields)))


def to_vector(params: Params, fields: Sequence[str] = ("weights",)) -> jax.Array:
    """Concatenate the chosen fields (in the given order, row-major) into a flat (P,) vector."""
    return ravel(tuple(getattr(params, f) for f in _check_fields(fields)))


def from_vector(config: Config, vector: jax.Array, template: Params, fields: Sequence[str] = ("weights",)) -> Params:
    """Inverse of :func:`to_vector`: the chosen fields from ``vector`` (P,), the rest from ``template``.

    The fields take the template's shapes and dtypes.
    """
    fields = _check_fields(fields)
    size = vector_size(config, fields)
    if vector.shape != (size,):
        raise ValueError(f"vector has shape {vector.shape}; expected ({size},) for fields={fields}")
    values = fields_layout(template, fields).unravel(vector)
    return dataclasses.replace(template, **dict(zip(fields, values, strict=True)))
