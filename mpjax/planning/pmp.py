"""Planning movement primitives (PMP): a learned via-point cost, planned by AICO (thesis Ch. 8).

A PMP does not parametrise a trajectory; it parametrises the **intrinsic cost** of a
stochastic optimal control problem, and a planner (:mod:`mpjax.planning.aico`) turns it, with
a dynamics model, into a time-varying linear feedback controller. Policy search (CMA-ES)
learns the cost parameters θ from the extrinsic cost C(τ) of rollouts (thesis Fig. 8.2).

Notation (n state, m control dimensions, P = n/2 positions; T planning steps of Δt; N phases):

  l(x_t, u_t, t; θ) = (x_t − g[i])ᵀ R[i] (x_t − g[i]) + u_tᵀ H[i] u_t     in phase i          (Eq. 8.3)
      phase i holds the steps t with Σ_{j<i} d[j] < t Δt ≤ Σ_{j≤i} d[j] (t = 0 belongs to phase 1)
  R[i] = diag(b^{r[i]}),  H[i] = diag(b^{h[i]})     importance factors in log space, base b
  at the last step of each phase (the via-point, t = k_i) the state cost is multiplied by 1/Δt
  relative to the other steps of the phase (see ``state_weighting`` below)
  θ = [d[1], g[1], r[1], h[1], …, d[N], g[N], r[N], h[N]]                                      (Eq. 8.4)
  g[i] = [via-point positions (P), 0 (P)]   via-point velocities fixed to zero
  g[N] = the known final state (not learned); d[N] = T Δt − Σ_{i<N} d[i]

So the learned vector has (N − 1)(1 + P) + N (n + m) entries: 8 for the via-point task
(n = 2, m = 1) and 29 for the 4-link balancer (n = 8, m = 4) with N = 2 (spec §8.2).

**Chosen** (the texts are silent or inconsistent):

* **How the 1/Δt enters** (``Config.state_weighting``). Read literally, Eq. 8.3 charges R[i]
  at every step of phase i and R[i]/Δt at its last step. With Table 8.1's "optimal" θ
  (log₁₀ r[1] = [5, 0], log₁₀ h[1] = −2.3) that reading pulls the point mass to −0.2 with
  precision 10⁵ at *every* step of the first phase and scores ≈ 4400 (best hand-set r[2], h[2]
  over a grid; measured), far from the thesis' 1173 for this θ. Reading the state cost as a
  time integral, R[i]·Δt per in-phase step and R[i] at the via-point step ("multiplied by
  1/Δt" relative to the others), Table 8.1's θ reproduces the extrinsic cost's own weights:
  10⁵ on the via-point position and 0.005 = 5·dt·0.1 on u² per step, which is why the thesis
  calls it optimal for this LQG task. ``"integrated"`` (the default) is that reading; the
  control cost is charged per step in both (h[1] = 0.005 already holds the extrinsic dt).

* **Log base b = 10.** Eq. 8.3 writes exp, but Table 8.1's optimal log h[1] = −2.3 matches the
  extrinsic control weight 5·dt·0.1 = 0.005 = 10^{−2.3} and lies inside Table 8.4's bounds
  [10⁻⁴, 10⁻²] only in base 10 (e^{−2.3} ≈ 0.1 does not); Tables 8.4 and 8.7 give the bounds of
  r and h in linear scale (spec §5 item 12). ``Config.log_base`` switches.
* **The search vector** z ∈ [0, 1]^D maps linearly to d and g within their bounds and
  log-linearly to r and h (CMA searches the log importance factors, normalised to their
  bounds); CMA's "exploration rate" 0.1 is its initial σ on z (spec §5 item 15). θ is stored
  with r and h as log_b values, so z ↦ θ is the linear map of a :class:`mpjax.params.Box`
  (:func:`unit_box`, raveled once per problem) followed by :func:`from_vector`.
* **Phase steps** k_i = round(Σ_{j≤i} d[j] / Δt), clipped to [1, T − 1] for i < N; k_N = T.
  The cost is piecewise constant in d between steps.
* **The controls** u_t (t < T) pay the control cost of the phase of step t.
* **Initial trajectory** for AICO: the straight line in state space x₀ → g[1] at k_1 → … →
  g[N] at T (Algorithm 2's "direct path from via-point to via-point"), zero controls.
* 4-link r ordering: Table 8.7 lists the bounds as (angle, velocity) pairs per joint; θ stores
  r in the state order [q (P), q̇ (P)] with the angle bounds on q and the velocity bounds on q̇.

References: G. Neumann (2012), thesis Ch. 8; E. Rückert, G. Neumann, M. Toussaint, W. Maass
(2013), Learned graphical models for probabilistic planning provide a new class of movement
primitives, Frontiers in Computational Neuroscience.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, Literal, Protocol

import jax
import jax.numpy as jnp
import numpy as np
import numpy.typing as npt
from jax.sharding import Mesh
from jax.typing import ArrayLike, DTypeLike

from mpjax import rollout as ro
from mpjax import sharding
from mpjax._struct import config_dataclass, pytree_dataclass
from mpjax.params import Box, Layout, layout, ravel, tree_box
from mpjax.planning import aico
from mpjax.types import Key, PyTree, Task, Trajectory

STATE_WEIGHTINGS = ("integrated", "literal")


@config_dataclass
class Config:
    """Static sizes of a PMP.

    Attributes:
      n_state: n (even: positions then velocities).
      n_control: m.
      n_steps: T planning steps.
      dt: Δt of the planner (s).
      n_phases: N ≥ 1.
      log_base: base b of the importance factors R = diag(b^r), H = diag(b^h).
      state_weighting: ``"integrated"`` (in-phase state cost R·Δt, via-point step R) or
        ``"literal"`` (in-phase R, via-point step R/Δt); module docstring.
    """

    n_state: int
    n_control: int
    n_steps: int
    dt: float
    n_phases: int = 2
    log_base: float = 10.0
    state_weighting: str = "integrated"

    def __post_init__(self) -> None:
        if self.state_weighting not in STATE_WEIGHTINGS:
            raise ValueError(
                f"pmp.Config.state_weighting={self.state_weighting!r} is not known; "
                f"allowed: {', '.join(STATE_WEIGHTINGS)}"
            )
        for name, minimum in (("n_state", 2), ("n_control", 1), ("n_steps", 2), ("n_phases", 1)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < minimum:
                raise ValueError(f"pmp.Config.{name}={v!r} must be an integer ≥ {minimum}")
        if self.n_state % 2:
            raise ValueError(f"pmp.Config.n_state={self.n_state} must be even (positions, then velocities)")
        if not float(self.dt) > 0:
            raise ValueError(f"pmp.Config.dt={self.dt!r} must be > 0")
        if not float(self.log_base) > 1:
            raise ValueError(f"pmp.Config.log_base={self.log_base!r} must be > 1")

    @property
    def n_positions(self) -> int:
        return self.n_state // 2

    @property
    def n_search(self) -> int:
        """D, the length of the learned vector θ (Eq. 8.4 without g[N] and d[N])."""
        n, m, p, N = self.n_state, self.n_control, self.n_positions, self.n_phases
        return (N - 1) * (1 + p) + N * (n + m)

    @property
    def duration(self) -> float:
        return self.n_steps * self.dt


@pytree_dataclass
class Theta:
    """PMP parameters θ (one PMP; vmap for a population).

    Attributes:
      durations: (N − 1,) d[1 … N − 1] (s).
      via_points: (N − 1, P) positions of g[1 … N − 1].
      log_r: (N, n) log_b of the state precisions r[i].
      log_h: (N, m) log_b of the control precisions h[i].
    """

    durations: jax.Array
    via_points: jax.Array
    log_r: jax.Array
    log_h: jax.Array


@pytree_dataclass
class Bounds:
    """Box of θ: ``low``, ``high`` (:class:`Theta`; r and h as log_b values)."""

    low: Theta
    high: Theta


def _check_theta_shapes(config: Config, theta: Theta) -> None:
    N, p, n, m = config.n_phases, config.n_positions, config.n_state, config.n_control
    want = {"durations": (N - 1,), "via_points": (N - 1, p), "log_r": (N, n), "log_h": (N, m)}
    for name, shape in want.items():
        got = tuple(np.shape(getattr(theta, name)))
        if got != shape:
            raise ValueError(f"Theta.{name} has shape {got}; expected {shape}")


def make_theta(
    config: Config,
    durations: ArrayLike,
    via_points: ArrayLike,
    log_r: ArrayLike,
    log_h: ArrayLike,
    dtype: DTypeLike = jnp.float32,
) -> Theta:
    """A :class:`Theta` from array-likes (broadcast to the config's shapes; checks them)."""
    N, p, n, m = config.n_phases, config.n_positions, config.n_state, config.n_control

    def c(v: ArrayLike, shape: tuple[int, ...], name: str) -> jax.Array:
        try:
            return jnp.broadcast_to(jnp.asarray(v, dtype), shape)
        except (ValueError, TypeError):
            raise ValueError(f"Theta.{name} has shape {np.shape(v)}; expected {shape} (or broadcastable)") from None

    theta = Theta(
        durations=c(durations, (N - 1,), "durations"),
        via_points=c(via_points, (N - 1, p), "via_points"),
        log_r=c(log_r, (N, n), "log_r"),
        log_h=c(log_h, (N, m), "log_h"),
    )
    _check_theta_shapes(config, theta)
    return theta


def make_bounds(
    config: Config,
    duration: tuple[ArrayLike, ArrayLike],
    via_point: tuple[ArrayLike, ArrayLike],
    r: tuple[npt.ArrayLike, npt.ArrayLike],
    h: tuple[npt.ArrayLike, npt.ArrayLike],
    dtype: DTypeLike = jnp.float32,
) -> Bounds:
    """Bounds from linear-scale boxes (as the thesis' tables give them).

    Args:
      duration: (low, high) of each d[i] (s).
      via_point: (low (P,), high (P,)) of the via-point positions.
      r: (low (n,), high (n,)) of the state precisions (linear scale, > 0).
      h: (low (m,), high (m,)) of the control precisions (linear scale, > 0).
    """
    log = lambda v: np.log(np.asarray(v, float)) / math.log(config.log_base)  # noqa: E731
    for name, (lo, hi) in (("duration", duration), ("via_point", via_point), ("r", r), ("h", h)):
        if np.any(np.asarray(lo, float) > np.asarray(hi, float)):
            raise ValueError(f"{name} bounds: low={np.asarray(lo).tolist()} > high={np.asarray(hi).tolist()}")
    for name, (lo, _) in (("r", r), ("h", h)):
        if np.any(np.asarray(lo, float) <= 0):
            raise ValueError(f"{name} bounds must be > 0 (linear scale); got low={np.asarray(lo).tolist()}")
    low = make_theta(config, duration[0], via_point[0], log(r[0]), log(h[0]), dtype)
    high = make_theta(config, duration[1], via_point[1], log(r[1]), log(h[1]), dtype)
    return Bounds(low=low, high=high)


def via_point_task_bounds(config: Config, dtype: DTypeLike = jnp.float32) -> Bounds:
    """Table 8.4 (1-D via-point task): d ∈ [0.05, 0.4], g ∈ [−2, 2], r ∈ [1, 10⁶] × [10⁻⁶, 10⁴], h ∈ [10⁻⁴, 10⁻²]."""
    return make_bounds(config, (0.05, 0.4), (-2.0, 2.0), ([1.0, 1e-6], [1e6, 1e4]), (1e-4, 1e-2), dtype)


def balance_bounds(
    config: Config, joint_low: ArrayLike, joint_high: ArrayLike, dtype: DTypeLike = jnp.float32
) -> Bounds:
    """Table 8.7 (4-link balancing): d ∈ [0.1, 4.6]; g within the joint ranges (Table 8.6);
    r ∈ [10⁻², 10⁴] for angles, [10⁻⁴, 10²] for velocities; h ∈ [10⁻⁹, 10⁻³]."""
    p = config.n_positions
    r_low = np.concatenate([np.full(p, 1e-2), np.full(p, 1e-4)])
    r_high = np.concatenate([np.full(p, 1e4), np.full(p, 1e2)])
    return make_bounds(config, (0.1, 4.6), (joint_low, joint_high), (r_low, r_high), (1e-9, 1e-3), dtype)


# ---------------------------------------------------------------------------------------
# θ ⇄ the flat normalised search vector z ∈ [0, 1]^D


def theta_layout(config: Config, dtype: Any = jnp.float32) -> Layout:
    """The :class:`~mpjax.params.Layout` of one θ: [d, g (row-major), r (row-major), h (row-major)], D entries."""
    N, p, n, m = config.n_phases, config.n_positions, config.n_state, config.n_control
    shapes = {"durations": (N - 1,), "via_points": (N - 1, p), "log_r": (N, n), "log_h": (N, m)}
    specs: dict[str, Any] = {name: jax.ShapeDtypeStruct(shape, dtype) for name, shape in shapes.items()}
    return layout(Theta(**specs))


def to_vector(theta: Theta) -> jax.Array:
    """(D,) [d, g (row-major), r (row-major), h (row-major)] of one θ (the :class:`Theta` field order)."""
    return ravel(theta)


def from_vector(config: Config, vector: jax.Array) -> Theta:
    """Inverse of :func:`to_vector` (the leaves keep the vector's dtype)."""
    vector = jnp.asarray(vector)
    if vector.shape != (config.n_search,):
        raise ValueError(f"vector has shape {vector.shape}; expected ({config.n_search},)")
    return theta_layout(config, vector.dtype).unravel(vector)


def unit_box(bounds: Bounds) -> Box:
    """The :class:`~mpjax.params.Box` of θ's bounds, raveled once (linear in the stored scale:
    d, g as they are, r and h as log_b values)."""
    return tree_box(bounds.low, bounds.high)[0]


def _box(config: Config, bounds: Bounds | Box) -> Box:
    box = bounds if isinstance(bounds, Box) else unit_box(bounds)
    if box.size != config.n_search:
        raise ValueError(f"bounds have {box.size} entries; expected n_search={config.n_search}")
    return box


def from_normalized(config: Config, bounds: Bounds | Box, z: jax.Array) -> Theta:
    """θ = low + z ⊙ (high − low) in the stored scale (linear d, g; log_b r, h), z (D,).

    ``bounds``: the :class:`Bounds`, or their :func:`unit_box` (built once for a population).
    """
    return from_vector(config, _box(config, bounds).from_unit(z))


def to_normalized(config: Config, bounds: Bounds | Box, theta: Theta) -> jax.Array:
    """(D,) z of θ (inverse of :func:`from_normalized`; 0 where a bound is degenerate)."""
    return _box(config, bounds).to_unit(to_vector(theta))


# ---------------------------------------------------------------------------------------
# The intrinsic cost and the plan


def phase_steps(config: Config, theta: Theta) -> jax.Array:
    """(N,) int32 k_i, the last step of each phase (the via-point steps; k_N = T)."""
    ends = jnp.cumsum(theta.durations) / config.dt
    inner = jnp.clip(jnp.round(ends), 1, config.n_steps - 1).astype(jnp.int32)
    return jnp.concatenate([inner, jnp.full((1,), config.n_steps, jnp.int32)])


def goals(config: Config, theta: Theta, final_state: jax.Array) -> jax.Array:
    """(N, n) g[i]: via-point positions with zero velocity, then the known final state."""
    vias = jnp.concatenate([theta.via_points, jnp.zeros_like(theta.via_points)], axis=1)
    return jnp.concatenate([vias, final_state[None].astype(vias.dtype)], axis=0)


def make_cost(
    config: Config, theta: Theta, final_state: jax.Array, state_scales: tuple[ArrayLike, ArrayLike] | None = None
) -> aico.Cost:
    """The intrinsic cost ``l(x (n,), u (m,), t () int32) -> ()`` of Eq. 8.3 for :func:`aico.solve`.

    ``state_scales=(in_phase, via_point)`` replaces the factors on the state cost that
    ``config.state_weighting`` sets (``"integrated"``: (Δt, 1), ``"literal"``: (1, 1/Δt)); scalars,
    traced or not — for studies of the reading (``tasks/experiments/pmp_via_point.py``)."""
    _check_theta_shapes(config, theta)
    ks = phase_steps(config, theta)
    g = goals(config, theta, final_state)
    base = jnp.asarray(config.log_base, theta.log_r.dtype)
    R, H = base**theta.log_r, base**theta.log_h  # (N, n), (N, m) diagonals

    def cost(x: jax.Array, u: jax.Array, t: jax.Array) -> jax.Array:
        i = jnp.minimum(jnp.sum(t > ks), config.n_phases - 1)  # phase of step t
        e = x - g[i]
        via = jnp.any(t == ks)
        # The via-point step weighs 1/Δt times an in-phase step (module docstring).
        if state_scales is not None:
            scale = jnp.where(via, jnp.asarray(state_scales[1], R.dtype), jnp.asarray(state_scales[0], R.dtype))
        elif config.state_weighting == "integrated":
            scale = jnp.where(via, 1.0, config.dt)
        else:
            scale = jnp.where(via, 1.0 / config.dt, 1.0)
        return scale * jnp.sum(R[i] * e * e) + jnp.sum(H[i] * u * u)

    return cost


def initial_trajectory(
    config: Config, theta: Theta, x0: jax.Array, final_state: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """(states (T + 1, n), controls (T, m)): the direct path through the via-points, zero controls."""
    states = aico.straight_line(x0, goals(config, theta, final_state), phase_steps(config, theta), config.n_steps)
    return states, jnp.zeros((config.n_steps, config.n_control), x0.dtype)


def plan(
    config: Config,
    aico_config: aico.Config,
    aico_params: aico.Params,
    theta: Theta,
    dynamics: aico.Dynamics,
    x0: jax.Array,
    final_state: jax.Array,
    limits: aico.Limits | None = None,
    linearization: Callable[[jax.Array, jax.Array], tuple[jax.Array, jax.Array, jax.Array]] | None = None,
) -> aico.Plan:
    """AICO's plan (controller u_t = o_t + O_t x_t) for the PMP θ from x₀.

    Args:
      config: the PMP's sizes; ``aico_config``, ``aico_params``: the planner's settings.
      theta: one :class:`Theta` (vmap this function over a population).
      dynamics: the planner's model ``F(x, u) -> x_next`` (the true model, or a learned one).
      x0: (n,) start state; final_state: (n,) the known g[N].
      limits: torque / joint limits (the known constraints c_p of Eq. 8.2).
      linearization: optional batched linearisation (see :func:`aico.solve`).
    """
    if x0.shape != (config.n_state,) or final_state.shape != (config.n_state,):
        raise ValueError(f"x0 {x0.shape} and final_state {final_state.shape} must be ({config.n_state},)")
    states, controls = initial_trajectory(config, theta, x0, final_state)
    return aico.solve(
        aico_config,
        aico_params,
        dynamics,
        make_cost(config, theta, final_state),
        x0,
        states,
        controls,
        limits,
        linearization,
    )


# ---------------------------------------------------------------------------------------
# Policy search over θ: plan every sample with AICO, execute it on the task


@pytree_dataclass
class Problem:
    """What the planner knows of a task: its start, goal, constraints and model.

    Attributes:
      x0: (n,) start state of the plan (the post-push state for the balancer).
      final_state: (n,) g[N].
      limits: the known constraints (:class:`aico.Limits`) or None.
      model: a pytree the ``dynamics`` callable of :func:`make_evaluate` receives (e.g. a
        learned LWR model's data); ``None`` for a fixed model.
    """

    x0: jax.Array
    final_state: jax.Array
    limits: aico.Limits | None
    model: object = None


class _ConfiguredTask(Task, Protocol):
    """A :class:`~mpjax.types.Task` with the analytic tasks' ``config`` (its ``dt`` and ``horizon``)."""

    @property
    def config(self) -> Any: ...


def rollout_keys(key: Key, n_samples: int, n_rollouts: int) -> jax.Array:
    """(λ, n, …) the episode keys of the λ·n rollouts that :func:`make_evaluate`'s ``evaluate``
    runs under ``key`` (with :func:`mpjax.rollout.environment_keys`, what reached the plant)."""
    keys = ro.episode_keys(key, n_samples * n_rollouts)
    return keys.reshape(n_samples, n_rollouts, *keys.shape[1:])


def make_evaluate(
    task: _ConfiguredTask,
    config: Config,
    bounds: Bounds,
    aico_config: aico.Config,
    aico_params: aico.Params,
    dynamics: Callable[..., jax.Array],
    n_rollouts: int = 1,
    *,
    normalized: bool = True,
    mesh: Mesh | Literal["auto"] | None = None,
    record: ro.Record = "summary",
    linearization: Callable[[PyTree, jax.Array, jax.Array], tuple[jax.Array, jax.Array, jax.Array]] | None = None,
    plan_batching: str = "auto",
) -> Callable[[Key, jax.Array, Problem], tuple[jax.Array, aico.Plan, Trajectory]]:
    """``evaluate(key, Z (λ, D), problem) -> (costs (λ,), plans, trajectories)`` for one generation of PMP learning.

    Each sample θ_j is planned with AICO on ``dynamics`` (``F(x, u)`` or, when the problem
    carries a model, ``F(model, x, u)``), its controller executed ``n_rollouts`` times on the
    (noisy) task through the rollout engine, and its cost is the mean extrinsic cost −return
    (+inf where a rollout or the plan is non-finite). All λ plans and λ·n rollouts are one
    compiled computation (thesis Fig. 8.2: all samples of an iteration use the same model).

    Args:
      task: the task executed (its dt must be the planner's Δt).
      config, bounds: the PMP's sizes and the box of θ.
      aico_config, aico_params: the planner's settings.
      dynamics: the planner's model (module docstring of :mod:`mpjax.planning.aico`).
      n_rollouts: rollouts per sample (thesis: 20 for the noisy via-point task, else 1).
      normalized: samples are z ∈ [0, 1]^D (True) or :func:`to_vector` θ (False).
      mesh: ``None`` (default: one device), ``"auto"`` (all local devices) or a 1-D
        :class:`jax.sharding.Mesh`: the λ plans (:func:`aico.map_problems`) and the λ·n rollouts
        (:func:`mpjax.rollout.rollout_population`) sharded over its devices, inside the caller's
        ``jit`` too (:mod:`mpjax.sharding`). The costs equal the one-device ones to float32
        rounding (rtol 10⁻⁴ measured on 4 forced host devices; a plan whose AICO stopping test
        sits at the tolerance may take one iteration more or less).
      record: the rollouts' record (``"full"`` to learn a model from them); trajectories (λ, n, …).
      linearization: ``linearization(model, xs, us)``, the batched linearisation
        :func:`aico.solve` uses instead of autodiff of ``dynamics`` (``model`` the problem's,
        None for a problem without one: e.g. an MJX twin's :meth:`mpjax.sim.MirrorTask.linearize`).
      plan_batching: how the λ plans run (:func:`aico.map_problems`): ``"vmap"`` in lock-step,
        ``"map"`` one after another, ``"auto"`` (default) map on the CPU, vmap elsewhere.
    """
    if plan_batching not in aico.BATCHINGS:
        raise ValueError(f"plan_batching={plan_batching!r} is not known; allowed: {', '.join(aico.BATCHINGS)}")
    if isinstance(n_rollouts, bool) or not isinstance(n_rollouts, int | np.integer) or n_rollouts < 1:
        raise ValueError(f"n_rollouts={n_rollouts!r} must be an integer ≥ 1")
    if abs(float(task.spec.dt) - config.dt) > 1e-12:
        raise ValueError(f"the task's dt={task.spec.dt} differs from the planner's dt={config.dt}")
    if task.spec.horizon != config.n_steps:
        raise ValueError(f"the task's horizon={task.spec.horizon} differs from the planner's n_steps={config.n_steps}")
    box = _box(config, bounds)  # raveled once for every generation and sample
    mesh = sharding.resolve_mesh(mesh)  # "auto" resolved once: every call traces the same placement

    def evaluate(key: Key, samples: jax.Array, problem: Problem) -> tuple[jax.Array, aico.Plan, Trajectory]:
        if samples.ndim != 2 or samples.shape[1] != config.n_search:
            raise ValueError(f"samples have shape {tuple(samples.shape)}; expected (λ, {config.n_search})")
        lam = samples.shape[0]
        to_vector_of = box.from_unit if normalized else (lambda v: v)
        thetas = jax.vmap(lambda s: from_vector(config, to_vector_of(s)))(samples)
        model_dyn = dynamics
        if problem.model is not None:
            model_dyn = lambda x, u: dynamics(problem.model, x, u)  # noqa: E731
        model_lin = None if linearization is None else lambda xs, us: linearization(problem.model, xs, us)

        def one(theta: Theta) -> aico.Plan:
            return plan(
                config,
                aico_config,
                aico_params,
                theta,
                model_dyn,
                problem.x0,
                problem.final_state,
                problem.limits,
                model_lin,
            )

        plans = aico.map_problems(one, thetas, plan_batching, mesh=mesh)
        keys = rollout_keys(key, lam, n_rollouts)
        traj = ro.rollout_population(keys, task, aico.controller_policy, plans.controller, record=record, mesh=mesh)
        cost = -traj.episode_return.astype(samples.dtype)
        cost = jnp.where(jnp.isnan(cost), jnp.inf, cost)
        return jnp.mean(cost, axis=1), plans, traj

    return evaluate
