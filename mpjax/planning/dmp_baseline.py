"""The DMP baseline of thesis Ch. 8: a Pastor DMP tracked by a controller, learned by CMA or PI².

Thesis Ch. 8 (spec §8.6, appendix "Dynamic Movement Primitives") compares the planning
movement primitives with a DMP whose desired trajectory is tracked by a feedback controller.
This module turns a parameter vector θ into that controller and executes it on a task through
the rollout engine (:mod:`mpjax.rollout`), so that a policy-search method evaluates a whole
population of θ in one jitted call.

Notation (D degrees of freedom = the task's action size; K basis functions per DoF; T steps of
Δt = the task's dt):

  θ = [w (D·K), k_pos (D), k_vel (D)]           learned parameters, KD + 2D of them (§8.6):
                                                via-point (D = 1, K = 10) 12, balance-4link
                                                (D = 4, K = 10) 48; w[d·K + i] = weights[d, i]
  y_t, ẏ_t (, ÿ_t)  the DMP's desired trajectory on t_n = n Δt, n = 0 … T (Pastor form,
                    :mod:`mpjax.primitives.dmp`):
                    τ ż = α_zβ_z(g − y) − α_z z − α_zβ_z(g − y₀) s + f(s),  τ ẏ = z,  τ ṡ = −α_s s
  q_t, q̇_t          the task's joint positions and velocities (its observation starts [q, q̇])
  q̈_des = diag(k_pos)(y_t − q_t) + diag(k_vel)(ẏ_t − q̇_t) [+ ÿ_t]          (thesis Eq. 5.1, §8.6)
  u_t               the action: q̈_des itself for a point mass of unit mass ("acceleration", the
                    via-point task φ̈ = u), or the torque of torque-constrained inverse dynamics
                    with the **true** model ("constrained_id", an n-link chain; 25 projected-
                    gradient iterations, :func:`mpjax.primitives.tracking.constrained_inverse_dynamics`)
  z ∈ [0, 1]ⁿ       the normalised search vector, θ = low + z ⊙ (high − low)

Bounds (Table 8.3): w ∈ [−100, 100], k_pos, k_vel ∈ [0, 100]. The thesis' CMA "exploration
rate" (§8.5: 0.05 via-point DMP, 0.1 balancing DMP) is read as the initial step size σ₀ on the
parameters normalised to these bounds (spec §5 item 15), i.e. CMA searches z.

Task constants. Nothing here is keyed by a task: the caller passes the DMP's constants (a
:class:`~mpjax.primitives.dmp.Preset`), the goal, the chain model for inverse dynamics and the
exploration rate. The thesis' values for its two tasks (Tables 8.2 and 8.5, the §8.5 rates) live
with the tasks, ``tasks/dmp_presets.py``, which also builds the setup of each task.

Design (**chosen** where the texts are silent; spec §5 items 15–17):

* **The trajectory is precomputed.** Given θ, the DMP's trajectory does not depend on the
  robot (no coupling term), so it is computed for the whole horizon before the rollout with the
  DMP's closed-form (``"linear"``) solver, whose τ-dependent response basis is shared by the
  whole population; the policy looks y_t, ẏ_t up at step t. One trajectory per θ; the n noisy
  rollouts of a θ share it.
* **Start, goal, τ.** y₀ is the task's start posture (both tasks start deterministically:
  via-point φ₀ = 0, balance-4link upright q = 0), ẏ₀ = 0 (the DMP starts at rest, z₀ = 0, also
  after the push; the learned k_vel decides how hard the push is damped). The goal g is the
  task's final goal (via-point g_T = 1, balance upright 0), an argument of :func:`make_setup`:
  generalisation to a new goal changes only the point attractor g (thesis §8.8). τ and α_z, β_z,
  α_s, K are those of the ``preset`` argument (Tables 8.2 and 8.5 for the thesis' tasks).
* **Basis functions.** Centres equally spaced in the range of the phase over the movement,
  s ∈ [exp(−α_s T Δt / τ), 1] (the thesis: "equally spaced in the range of s"), widths such that
  neighbours cross at 0.5 (:data:`OVERLAP`; σ_i² is not given; :func:`make_setup` passes it
  unless ``overlap=`` is given, :class:`~mpjax.primitives.dmp.Config` defaults to
  movement_primitives' 0.8). With both tasks' constants s(T) = e⁻⁵, so the last centres
  sit where s ≈ 0 and need large weights (thesis §8.8 on PI²). ``centers="time"`` (equally
  spaced in time) is offered: on the via-point task only two phase-spaced centres cover
  t > 0.2 s, so imitating a spline through the via-point fits it to 0.12 at best (ridge) against
  0.01 with time-spaced centres; CMA from the box centre (σ₀ = 0.05, 1000 generations,
  noise-free) measured best costs 795 or 2744 (phase, two local optima over 4 runs) and 732
  (time, all 4 runs).
* **No feed-forward** ÿ by default (as the thesis writes q̈_des); ``feedforward=True`` adds it.
* **Initial mean** of the search: the box centre z = 0.5, i.e. w = 0 (the plain point attractor
  from y₀ to g: the DMPs are learned from scratch) and mid-range gains k_pos = k_vel = 50.
* **Cost** of a θ: the mean extrinsic cost (−return) over ``n_rollouts`` noisy rollouts (the
  noisy via-point task averages 20, balancing 1). A non-finite rollout has return −inf (the
  engine), so its θ costs +inf, which the search drivers rank worst. Note that
  :func:`mpjax.search.base.run` counts samples (``evaluations``), not rollouts: the thesis'
  episode axis is ``evaluations · n_rollouts``.

PI² (thesis curve "DMP-PI2"). Step-based methods need a policy linear in the learned
parameters (spec §8.5), so PI² learns only w, with the gains held fixed (default
k_pos = 100, k_vel = 20 = 2√k_pos: critically damped tracking error dynamics at the upper gain
bound; **chosen**, the thesis gives no values). The DMP's trajectory is linear in w,
y_t = J^y_t w + y⁰_t (likewise ẏ, ÿ; J the exact Jacobian of the closed-form solver, y⁰ the
zero-weight trajectory), hence so is the desired acceleration:

  q̈_des,t = F_t w + k_t,   F_t = diag(k_pos) J^y_t + diag(k_vel) J^ẏ_t [+ J^ÿ_t],
  k_t = diag(k_pos)(y⁰_t − q_t) + diag(k_vel)(ẏ⁰_t − q̇_t) [+ ÿ⁰_t]

So the tracked DMP *is* a linear-Gaussian policy of :mod:`mpjax.search.step_based` in q̈_des,
with features F_t = ∂q̈_des,t / ∂w (:class:`TrackedDMPFeatures`). With parameter noise held
for the episode (Eq. 9.3, ``hold="episode"``, the default) each rollout executes exactly the
tracked DMP with weights w + ε, the thesis' DMP; ``hold="step"`` is Eq. 9.3 as written (the
noise then perturbs the whole desired trajectory at each step). The controller (identity or
constrained inverse dynamics) maps q̈_des to the action (:class:`TrackedDMPPolicy`); PI²
consumes the parameter noise ε, the features (projection, time weighting) and the per-step
costs, none of which the nonlinear controller changes. The exploration std of w is not given;
:func:`pi2_sigma` = exploration rate · (2 · 100) (10 via-point, 20 balancing) matches CMA's
initial exploration of w.

References: G. Neumann, PhD thesis (TU Graz 2012), Ch. 8 and its appendix; P. Pastor,
H. Hoffmann, T. Asfour, S. Schaal (ICRA 2009); N. Hansen et al. (2003); E. Theodorou, J. Buchli,
S. Schaal (2010).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike, DTypeLike

from mpjax import rollout as ro
from mpjax._checks import check_choice, check_float
from mpjax._struct import config_dataclass, field_names, pytree_dataclass
from mpjax.dynamics import nlink
from mpjax.params import Box, Layout, layout, make_box
from mpjax.primitives import dmp, tracking
from mpjax.search import base, step_based
from mpjax.types import Key, Task, Trajectory

CONTROLLERS = ("acceleration", "constrained_id")
CENTERS = dmp.CENTERS
WEIGHT_BOUND = 100.0  # Table 8.3: w ∈ [−100, 100]
GAIN_BOUNDS = (0.0, 100.0)  # Table 8.3: k_pos, k_vel ∈ [0, 100]
PI2_GAINS = (100.0, 20.0)  # k_pos, k_vel held fixed for PI² (module docstring)
OVERLAP = 0.5  # neighbouring basis functions cross at 0.5 (module docstring, "Basis functions")


@config_dataclass
class Config:
    """Static description of the DMP baseline.

    Attributes:
      dmp: the DMP (the preset's constants, ``dt`` = the task's dt, ``n_steps`` = the horizon,
        ``solver="linear"``).
      controller: ``"acceleration"`` (u = q̈_des, a unit point mass) or ``"constrained_id"``
        (torque-constrained inverse dynamics with the true chain model).
      feedforward: add the DMP's ÿ_t to q̈_des (the thesis: no).
      id_config: settings of the constrained inverse dynamics (thesis: 25 gradient iterations).
      weight_bound: w ∈ [−weight_bound, weight_bound] (Table 8.3: 100).
      gain_low, gain_high: k_pos, k_vel ∈ [gain_low, gain_high] (Table 8.3: [0, 100]).
    """

    dmp: dmp.Config
    controller: str = "acceleration"
    feedforward: bool = False
    id_config: tracking.ConstrainedIDConfig = tracking.ConstrainedIDConfig()
    weight_bound: float = WEIGHT_BOUND
    gain_low: float = GAIN_BOUNDS[0]
    gain_high: float = GAIN_BOUNDS[1]

    def __post_init__(self) -> None:
        if not isinstance(self.dmp, dmp.Config):
            raise ValueError(f"dmp_baseline.Config.dmp={self.dmp!r} must be a dmp.Config")
        if self.controller not in CONTROLLERS:
            raise ValueError(
                f"dmp_baseline.Config.controller={self.controller!r} is not known; allowed: {', '.join(CONTROLLERS)}"
            )
        if not isinstance(self.feedforward, bool | np.bool_):
            raise ValueError(f"dmp_baseline.Config.feedforward={self.feedforward!r} must be True or False")
        if not isinstance(self.id_config, tracking.ConstrainedIDConfig):
            raise ValueError(f"dmp_baseline.Config.id_config={self.id_config!r} must be a ConstrainedIDConfig")
        if not (math.isfinite(self.weight_bound) and self.weight_bound > 0):
            raise ValueError(f"dmp_baseline.Config.weight_bound={self.weight_bound!r} must be positive and finite")
        if not (math.isfinite(self.gain_low) and math.isfinite(self.gain_high) and 0 <= self.gain_low < self.gain_high):
            raise ValueError(
                f"Config gain bounds [{self.gain_low!r}, {self.gain_high!r}] must be finite with "
                "0 ≤ gain_low < gain_high"
            )

    @property
    def n_dims(self) -> int:
        """D."""
        return self.dmp.n_dims

    @property
    def n_basis(self) -> int:
        """K."""
        return self.dmp.n_basis

    @property
    def n_weights(self) -> int:
        """D·K."""
        return self.dmp.n_dims * self.dmp.n_basis

    @property
    def n_params(self) -> int:
        """KD + 2D, the length of θ and z."""
        return self.n_weights + 2 * self.n_dims


@pytree_dataclass
class Params:
    """What the baseline may sweep or vmap besides θ.

    Attributes:
      dmp: :class:`~mpjax.primitives.dmp.Params` with the start y₀ (D,), goal g (D,) and τ ();
        its weights are ignored (θ supplies them).
      model: the chain model used by the constrained inverse dynamics (the task's true model),
        or ``None`` for the ``"acceleration"`` controller.
    """

    dmp: dmp.Params
    model: nlink.ChainParams | None = None


@pytree_dataclass
class TrackingParams:
    """Parameters of one episode of :class:`TrackingPolicy` (batched: a leading axis on each leaf).

    Attributes:
      y, yd: (T + 1, D) desired positions and velocities on t_n = n Δt.
      ydd: (T + 1, D) desired accelerations (feed-forward), or ``None`` without feed-forward.
      k_pos, k_vel: (D,) gains.
      model: chain model for ``"constrained_id"`` or ``None``.
    """

    y: jax.Array
    yd: jax.Array
    ydd: jax.Array | None
    k_pos: jax.Array
    k_vel: jax.Array
    model: nlink.ChainParams | None = None


# ---------------------------------------------------------------------------------------------
# Setup


def start_posture(task: Task) -> jax.Array:
    """y₀ (D,): the positions of the task's start state (observation [q, q̇, ...], key 0).

    Both Ch. 8 tasks start deterministically; pass ``y0`` to :func:`make_setup` otherwise.
    """
    d = task.spec.action_dim
    return task.observe(task.reset(jax.random.PRNGKey(0)))[:d]


def _check_task(task: Task, d: int) -> None:
    spec = task.spec
    if spec.action_dim != d or spec.obs_dim < 2 * d:
        raise ValueError(
            f"the DMP baseline with n_dims={d} needs a task with action_dim={d} and an observation [q, q̇, ...] "
            f"of at least {2 * d} entries; task {spec.name!r} has action_dim={spec.action_dim}, obs_dim={spec.obs_dim}"
        )


def make_setup(
    task: Task,
    preset: dmp.Preset,
    *,
    goal: ArrayLike,
    y0: ArrayLike | None = None,
    model: nlink.ChainParams | None = None,
    controller: str | None = None,
    feedforward: bool = False,
    id_config: tracking.ConstrainedIDConfig | None = None,
    centers: str = "phase",
    horizon: int | None = None,
    **overrides: Any,
) -> tuple[Config, Params]:
    """The baseline's config and params for ``task`` (module docstring).

    Args:
      task: the task the DMP is executed on (D = its action size).
      preset: the DMP's constants (Pastor form, K, α_z, β_z, α_s, τ); the thesis' tasks' are
        in ``tasks/dmp_presets.py`` (Tables 8.2 and 8.5).
      goal: the point attractor g, () or (D,) (the task's final goal; thesis §8.8 changes it to
        generalise).
      y0: the DMP's start, () or (D,); default :func:`start_posture`.
      model: the chain model of the ``"constrained_id"`` controller (the task's true model), or
        ``None`` for a point mass.
      controller: one of :data:`CONTROLLERS`; default ``"constrained_id"`` where a ``model`` is
        given, else ``"acceleration"``.
      feedforward: add ÿ_t to q̈_des (thesis: no).
      id_config: constrained-ID settings; default ``ConstrainedIDConfig()`` (25 gradient iterations).
      centers: basis-centre placement, ``"phase"`` (thesis) or ``"time"``.
      horizon: steps T the trajectory covers; default the task's horizon.
      **overrides: fields of ``preset`` (``tau``, ``alpha_x``, ``n_basis``, ...) or further
        :class:`~mpjax.primitives.dmp.Config` fields (``phase_end``, ``overlap``, ``solver``, ...).

    Returns:
      (config, params).

    Raises:
      ValueError: a ``preset`` that is not a :class:`~mpjax.primitives.dmp.Preset`, an unknown
        controller/centre placement, ``"constrained_id"`` without a model, a task that does not
        fit, or bad shapes.
    """
    if not isinstance(preset, dmp.Preset):
        raise ValueError(
            f"preset={preset!r} must be a dmp.Preset (the DMP's constants; the thesis' tasks' are in "
            "tasks/dmp_presets.py)"
        )
    if model is not None and not isinstance(model, nlink.ChainParams):
        raise ValueError(f"model={type(model).__name__} must be an nlink.ChainParams (the task's chain) or None")
    spec = task.spec
    d = spec.action_dim
    _check_task(task, d)
    controller = ("acceleration" if model is None else "constrained_id") if controller is None else controller
    check_choice("controller", controller, CONTROLLERS)
    if controller == "constrained_id" and model is None:
        raise ValueError(
            f"controller='constrained_id' needs model= (the chain model of task {spec.name!r}, e.g. task.params.chain)"
        )
    check_choice("centers", centers, CENTERS)
    horizon = ro.check_rollout_args(task, "summary", horizon)
    fields = dict(overrides)
    preset = dataclasses.replace(preset, **{k: fields.pop(k) for k in field_names(preset) if k in fields})
    fields.setdefault("phase_end", math.exp(-preset.alpha_x * horizon * spec.dt / preset.tau))  # s at the end
    fields.setdefault("overlap", OVERLAP)  # not dmp.Config's default 0.8 (module docstring)
    fields.update(dt=spec.dt, n_steps=horizon, solver=fields.get("solver", "linear"), centers=centers)
    dmp_config = preset.config(d, **fields)
    dtype = task.action_low.dtype
    y0 = start_posture(task) if y0 is None else y0
    dmp_params = dmp.make_params(dmp_config, jnp.zeros((d, dmp_config.n_basis), dtype), y0, goal, tau=preset.tau)
    config = Config(
        dmp=dmp_config,
        controller=controller,
        feedforward=feedforward,
        id_config=tracking.ConstrainedIDConfig() if id_config is None else id_config,
    )
    return config, Params(dmp=dmp_params, model=model if controller == "constrained_id" else None)


# ---------------------------------------------------------------------------------------------
# θ, its bounds and the normalised search vector z


def bounds(config: Config) -> tuple[np.ndarray, np.ndarray]:
    """(low (n,), high (n,)) of θ = [w, k_pos, k_vel] (Table 8.3)."""
    nw, d = config.n_weights, config.n_dims
    low = np.concatenate([np.full(nw, -config.weight_bound), np.full(2 * d, config.gain_low)])
    high = np.concatenate([np.full(nw, config.weight_bound), np.full(2 * d, config.gain_high)])
    return low, high


def search_bounds(config: Config, mode: str = "clip") -> base.Bounds:
    """The unit box [0, 1]ⁿ of z for :func:`mpjax.search.base.run` (``mode``: see ``base.make_bounds``)."""
    return base.make_bounds(0.0, 1.0, mode=mode, n=config.n_params)


def theta_box(config: Config, dtype: Any = jnp.float32) -> Box:
    """The box of θ = [w, k_pos, k_vel] (Table 8.3, :func:`bounds`) as a :class:`~mpjax.params.Box` of ``dtype``."""
    low, high = bounds(config)
    return make_box(low, high, dtype=dtype)


def theta_layout(config: Config, dtype: Any = jnp.float32) -> Layout:
    """The :class:`~mpjax.params.Layout` of θ: (weights (D, K), k_pos (D,), k_vel (D,)), KD + 2D entries."""
    d, k = config.n_dims, config.n_basis
    return layout(tuple(jax.ShapeDtypeStruct(s, dtype) for s in ((d, k), (d,), (d,))))


def _check_last(name: str, x: jax.Array, n: int) -> None:
    if x.ndim < 1 or x.shape[-1] != n:
        raise ValueError(f"{name} has shape {tuple(x.shape)}; expected (..., {n}) (n = KD + 2D)")


def _float_dtype(x: jax.Array) -> Any:
    return x.dtype if jnp.issubdtype(x.dtype, jnp.floating) else jnp.float32


def from_normalized(config: Config, z: ArrayLike) -> jax.Array:
    """θ = low + z ⊙ (high − low) for z (..., n) → (..., n). No clipping (the drivers repair z)."""
    z = jnp.asarray(z)
    _check_last("z", z, config.n_params)
    return theta_box(config, _float_dtype(z)).from_unit(z)


def to_normalized(config: Config, theta: ArrayLike) -> jax.Array:
    """z = (θ − low) / (high − low) for θ (..., n) → (..., n), the inverse of :func:`from_normalized`."""
    theta = jnp.asarray(theta)
    _check_last("theta", theta, config.n_params)
    dtype = _float_dtype(theta)
    return theta_box(config, dtype).to_unit(theta.astype(dtype))


def split(config: Config, theta: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """θ (n,) → (weights (D, K), k_pos (D,), k_vel (D,)) (:func:`theta_layout`)."""
    theta = jnp.asarray(theta)
    if theta.shape != (config.n_params,):
        raise ValueError(f"theta has shape {tuple(theta.shape)}; expected ({config.n_params},) = (KD + 2D,)")
    return theta_layout(config, theta.dtype).unravel(theta)


def join(config: Config, weights: ArrayLike, k_pos: ArrayLike, k_vel: ArrayLike) -> jax.Array:
    """(weights (D, K), k_pos () or (D,), k_vel () or (D,)) → θ (n,) (:func:`theta_layout`)."""
    d = config.n_dims
    weights = jnp.asarray(weights)
    if weights.shape != (d, config.n_basis):
        raise ValueError(f"weights has shape {tuple(weights.shape)}; expected ({d}, {config.n_basis})")
    dtype = _float_dtype(weights)
    gains = [jnp.broadcast_to(jnp.asarray(k, dtype), (d,)) for k in (k_pos, k_vel)]
    return theta_layout(config, dtype).ravel((weights.astype(dtype), *gains))


def initial_mean(config: Config, dtype: DTypeLike = jnp.float32) -> jax.Array:
    """z₀ (n,): the box centre, w = 0 and k_pos = k_vel = (gain_low + gain_high)/2 (module docstring)."""
    return jnp.full((config.n_params,), 0.5, dtype)


# ---------------------------------------------------------------------------------------------
# The DMP's desired trajectory and the tracking policy


def desired_trajectory(
    config: Config, params: Params, weights: jax.Array
) -> tuple[jax.Array, jax.Array, jax.Array | None]:
    """The DMP's (y, ẏ, ÿ) on t_n = n Δt, n = 0 … T, for one set of weights.

    Args:
      weights: (D, K) forcing-term weights w.

    Returns:
      (y (T + 1, D), ẏ (T + 1, D), ÿ (T + 1, D) or ``None`` without feed-forward).
    """
    c = config.dmp
    p = dataclasses.replace(params.dmp, weights=jnp.asarray(weights, params.dmp.y0.dtype))
    traj = dmp.rollout(c, p)
    if not config.feedforward:
        return traj.y, traj.yd, None
    t = jnp.arange(c.n_steps + 1, dtype=traj.y.dtype) * c.dt
    x = dmp.forcing_phase(c, p.tau, t)
    ydd = jax.vmap(lambda y, yd, xn: dmp.acceleration(c, p, y, p.tau * yd, xn))(traj.y, traj.yd, x)
    return traj.y, traj.yd, ydd


def policy_params(config: Config, params: Params, theta: jax.Array) -> TrackingParams:
    """:class:`TrackingParams` of one θ (n,): its precomputed trajectory and gains (vmap for a population)."""
    weights, k_pos, k_vel = split(config, theta)
    y, yd, ydd = desired_trajectory(config, params, weights)
    return TrackingParams(y=y, yd=yd, ydd=ydd, k_pos=k_pos, k_vel=k_vel, model=params.model)


def control(
    controller: str,
    id_config: tracking.ConstrainedIDConfig,
    model: nlink.ChainParams | None,
    q: jax.Array,
    qd: jax.Array,
    qdd_des: jax.Array,
) -> jax.Array:
    """The action realising q̈_des (D,): itself (unit point mass) or constrained ID with ``model``."""
    if controller == "acceleration":
        return qdd_des
    if model is None:  # structural (a pytree leaf is None), so this raises at trace time
        raise ValueError("controller='constrained_id' needs a chain model; got model=None")
    return tracking.constrained_inverse_dynamics(model, q, qd, qdd_des, id_config)


@config_dataclass
class TrackingPolicy:
    """The tracked DMP as a rollout-engine policy: ``policy(TrackingParams, obs, t, key) -> u (D,)``.

    u_t = control(q̈_des), q̈_des = diag(k_pos)(y_t − q_t) + diag(k_vel)(ẏ_t − q̇_t) [+ ÿ_t] with
    [q, q̇] the first 2D observation entries (thesis Eq. 5.1, §8.6). Deterministic (the key is
    unused); the task adds the control noise.

    Attributes:
      n_dims: D.
      controller, id_config: as :class:`Config`.
    """

    n_dims: int
    controller: str = "acceleration"
    id_config: tracking.ConstrainedIDConfig = tracking.ConstrainedIDConfig()

    def __call__(self, params: TrackingParams, obs: jax.Array, t: jax.Array, key: Key) -> jax.Array:
        del key
        d = self.n_dims
        q, qd = obs[:d], obs[d : 2 * d]
        ydd = None if params.ydd is None else params.ydd[t]
        # thesis Eq. 5.1 / §8.6: q̈_des = diag(k_pos)(y_t − q_t) + diag(k_vel)(ẏ_t − q̇_t) [+ ÿ_t]
        qdd_des = tracking.desired_acceleration(q, qd, params.y[t], params.yd[t], params.k_pos, params.k_vel, ydd)
        return control(self.controller, self.id_config, params.model, q, qd, qdd_des)


def policy(config: Config) -> TrackingPolicy:
    """The :class:`TrackingPolicy` of ``config`` (hashable: a static argument of the rollout)."""
    return TrackingPolicy(n_dims=config.n_dims, controller=config.controller, id_config=config.id_config)


def _check_fit(task: Task, config: Config, horizon: int | None) -> int:
    _check_task(task, config.n_dims)
    horizon = ro.check_rollout_args(task, "summary", horizon)
    if abs(task.spec.dt - config.dmp.dt) > 1e-12 * max(1.0, task.spec.dt):
        raise ValueError(f"dmp.Config.dt={config.dmp.dt!r} must equal the task's dt={task.spec.dt!r}")
    if horizon > config.dmp.n_steps:
        raise ValueError(
            f"horizon={horizon} exceeds the DMP trajectory's n_steps={config.dmp.n_steps}; build the setup with "
            "make_setup(task, horizon=...)"
        )
    return horizon


def make_evaluate(
    task: Task,
    config: Config,
    params: Params,
    n_rollouts: int = 1,
    *,
    normalized: bool = True,
    horizon: int | None = None,
    mesh: Any = None,
) -> Callable[[Key, jax.Array], jax.Array]:
    """``evaluate(key, Z (λ, n)) -> costs (λ,)`` for :func:`mpjax.search.base.run` (fitness methods).

    cost_j = mean over ``n_rollouts`` rollouts of the extrinsic cost −return of θ_j
    (:func:`from_normalized` of Z_j, or Z_j itself with ``normalized=False``); +inf where a
    rollout was non-finite. Jittable; one compiled call rolls out λ · n_rollouts episodes.

    Args:
      task: the task (the one ``config``/``params`` were made for).
      config, params: from :func:`make_setup`.
      n_rollouts: rollouts per sample (thesis: 20 for the noisy via-point task, 1 otherwise).
      normalized: samples are z ∈ [0, 1]ⁿ (True) or θ (False).
      horizon: steps per episode (default the task's; at most ``config.dmp.n_steps``).
      mesh: passed to :func:`mpjax.rollout.rollout_population` (default None: inside a learner's
        jit the enclosing computation places the batch).

    Raises:
      ValueError: ``n_rollouts`` < 1, a task that does not fit, or (at trace time) samples that
        are not (λ, n).
    """
    if isinstance(n_rollouts, bool) or not isinstance(n_rollouts, int | np.integer) or n_rollouts < 1:
        raise ValueError(f"n_rollouts={n_rollouts!r} must be an integer ≥ 1")
    n_rollouts = int(n_rollouts)
    horizon = _check_fit(task, config, horizon)
    pol = policy(config)

    def evaluate(key: Key, samples: jax.Array) -> jax.Array:
        samples = jnp.asarray(samples)
        if samples.ndim != 2 or samples.shape[1] != config.n_params:
            raise ValueError(f"samples have shape {tuple(samples.shape)}; expected (λ, {config.n_params})")
        lam = samples.shape[0]
        theta = from_normalized(config, samples) if normalized else samples
        population = jax.vmap(policy_params, in_axes=(None, None, 0))(config, params, theta)
        keys = ro.episode_keys(key, lam * n_rollouts)
        keys = keys.reshape(lam, n_rollouts, *keys.shape[1:])
        traj = ro.rollout_population(keys, task, pol, population, horizon=horizon, record="summary", mesh=mesh)
        cost = -traj.episode_return.astype(samples.dtype)  # (λ, n_rollouts); +inf where non-finite
        cost = jnp.where(jnp.isnan(cost), jnp.inf, cost)
        return jnp.mean(cost, axis=1)

    return evaluate


def rollouts(
    key: Key,
    task: Task,
    config: Config,
    params: Params,
    theta: jax.Array,
    n_rollouts: int,
    *,
    horizon: int | None = None,
    record: ro.Record = "full",
    mesh: Any = "auto",
) -> Trajectory:
    """``n_rollouts`` episodes of one θ (n,) (analysis: trajectories, variances, torques).

    Returns:
      a :class:`~mpjax.types.Trajectory` with a leading (n_rollouts,) axis.
    """
    horizon = _check_fit(task, config, horizon)
    tp = policy_params(config, params, jnp.asarray(theta))
    return ro.rollout_batch(
        ro.episode_keys(key, n_rollouts), task, policy(config), tp, horizon=horizon, record=record, mesh=mesh
    )


# ---------------------------------------------------------------------------------------------
# PI² on the weights (step-based; gains fixed)


@pytree_dataclass
class StepAux:
    """The data of :class:`TrackedDMPFeatures` (``PolicyParams.aux`` of the step-based record).

    Attributes:
      features: (T + 1, D, D·K) F_t = diag(k_pos) J^y_t + diag(k_vel) J^ẏ_t [+ J^ÿ_t] = ∂q̈_des,t/∂w.
      offset: (T + 1, D) diag(k_pos) y⁰_t + diag(k_vel) ẏ⁰_t [+ ÿ⁰_t] (the zero-weight trajectory).
      k_pos, k_vel: (D,) the fixed gains.
      model: chain model for ``"constrained_id"`` or ``None``.
    """

    features: jax.Array
    offset: jax.Array
    k_pos: jax.Array
    k_vel: jax.Array
    model: nlink.ChainParams | None = None


@config_dataclass
class TrackedDMPFeatures:
    """F_t, k_t of the tracked DMP's desired acceleration q̈_des = F_t w + k_t (module docstring).

    ``features(aux: StepAux, obs, t) -> (F (D, D·K), k (D,))`` with [q, q̇] the first 2D
    observation entries; k_t = offset_t − diag(k_pos) q_t − diag(k_vel) q̇_t.

    Attributes:
      n_dims, n_basis: D, K.
      dt, n_steps: the DMP's time grid (checked against the task).
    """

    n_dims: int
    n_basis: int
    dt: float
    n_steps: int

    @property
    def n_params(self) -> int:
        return self.n_dims * self.n_basis

    def check_task(self, task: Task) -> None:
        _check_task(task, self.n_dims)
        if abs(task.spec.dt - self.dt) > 1e-12 * max(1.0, task.spec.dt):
            raise ValueError(f"dmp.Config.dt={self.dt!r} must equal the task's dt={task.spec.dt!r}")
        if task.spec.horizon > self.n_steps:
            raise ValueError(f"the task's horizon={task.spec.horizon} exceeds the DMP's n_steps={self.n_steps}")

    def __call__(self, aux: StepAux, obs: jax.Array, t: jax.Array) -> tuple[jax.Array, jax.Array]:
        d = self.n_dims
        q, qd = obs[:d], obs[d : 2 * d]
        k = aux.offset[t] - aux.k_pos * q - aux.k_vel * qd  # q̈_des,t = F_t w + k_t (module docstring)
        return aux.features[t].astype(obs.dtype), k.astype(obs.dtype)


@config_dataclass
class TrackedDMPPolicy(step_based.LinearGaussianPolicy):
    """A :class:`~mpjax.search.step_based.LinearGaussianPolicy` in q̈_des followed by the controller.

    q̈_des = F_t (w + ε_w) + k_t (parameter noise, Eq. 9.3) is realised by ``controller``
    (identity or torque-constrained inverse dynamics with ``aux.model``); the record's extras
    (features, noise, grad_log) are those of the linear-Gaussian part.

    Attributes (besides the parent's ``features``, ``noise``, ``hold``):
      controller, id_config: as :class:`Config`.
    """

    controller: str = "acceleration"
    id_config: tracking.ConstrainedIDConfig = tracking.ConstrainedIDConfig()

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.controller not in CONTROLLERS:
            raise ValueError(
                f"TrackedDMPPolicy.controller={self.controller!r} is not known; allowed: {', '.join(CONTROLLERS)}"
            )

    def __call__(
        self, params: step_based.PolicyParams, obs: jax.Array, t: jax.Array, key: Key
    ) -> jax.Array | tuple[jax.Array, dict[str, jax.Array]]:
        out = step_based.LinearGaussianPolicy.__call__(self, params, obs, t, key)
        qdd_des, extras = out if isinstance(out, tuple) else (out, None)
        d = qdd_des.shape[0]
        u = control(self.controller, self.id_config, params.aux.model, obs[:d], obs[d : 2 * d], qdd_des)
        return u if extras is None else (u, extras)


def step_aux(
    config: Config, params: Params, k_pos: ArrayLike = PI2_GAINS[0], k_vel: ArrayLike = PI2_GAINS[1]
) -> StepAux:
    """The :class:`StepAux` of the tracked DMP with fixed gains (() or (D,) each).

    The Jacobians J = ∂(y, ẏ, ÿ)/∂w of the closed-form trajectory are exact (it is linear in w).
    """
    d, k = config.n_dims, config.n_basis
    dtype = params.dmp.y0.dtype
    kp = jnp.broadcast_to(jnp.asarray(k_pos, dtype), (d,))
    kv = jnp.broadcast_to(jnp.asarray(k_vel, dtype), (d,))

    def q_des(flat_w: jax.Array) -> jax.Array:  # (D·K,) → (T + 1, D): the feedback-free part of q̈_des (q = q̇ = 0)
        y, yd, ydd = desired_trajectory(config, params, flat_w.reshape(d, k))
        out = kp[None, :] * y + kv[None, :] * yd
        return out if ydd is None else out + ydd

    zeros = jnp.zeros((d * k,), dtype)
    return StepAux(
        features=jax.jacfwd(q_des)(zeros),  # (T + 1, D, D·K)
        offset=q_des(zeros),
        k_pos=kp,
        k_vel=kv,
        model=params.model,
    )


_step_aux = jax.jit(step_aux, static_argnums=0)  # one compiled call instead of an eager Jacobian


def pi2_policy(config: Config, noise: str = "parameter", hold: str = "episode") -> TrackedDMPPolicy:
    """The :class:`TrackedDMPPolicy` of ``config`` (PI²: parameter noise held per episode)."""
    features = TrackedDMPFeatures(
        n_dims=config.n_dims, n_basis=config.n_basis, dt=config.dmp.dt, n_steps=config.dmp.n_steps
    )
    return TrackedDMPPolicy(
        features=features, noise=noise, hold=hold, controller=config.controller, id_config=config.id_config
    )


def pi2_sigma(config: Config, exploration_rate: float) -> float:
    """PI²'s exploration std of w: the CMA exploration rate (σ₀ on z, thesis §8.5) times the width
    2·weight_bound of w's box, so that both explore w alike (module docstring).

    Raises:
      ValueError: an ``exploration_rate`` that is not a finite number in (0, 1].
    """
    check_float("exploration_rate", exploration_rate, 0.0, 1.0)
    return float(exploration_rate) * 2.0 * config.weight_bound


def make_pi2_evaluate(
    task: Task,
    config: Config,
    params: Params,
    sigma: ArrayLike,
    *,
    k_pos: ArrayLike = PI2_GAINS[0],
    k_vel: ArrayLike = PI2_GAINS[1],
    hold: str = "episode",
    horizon: int | None = None,
    mesh: Any = None,
) -> Callable[[Key, jax.Array], step_based.StepRollouts]:
    """``evaluate(key, W (E, D·K)) -> StepRollouts`` for :func:`mpjax.search.base.run` with PI².

    Each row of W is the mean weights w (PI²'s ``ask`` replicates it); every rollout draws its
    parameter noise ε ~ N(0, σ² I) and executes the tracked DMP with weights w + ε and the fixed
    gains (module docstring).

    Args:
      sigma: exploration std of w, scalar or (D·K,), e.g. :func:`pi2_sigma` of the task's exploration rate.
      k_pos, k_vel: the fixed gains, () or (D,) (default 100 and 20).
      hold: ``"episode"`` (default) or ``"step"``.
      horizon, mesh: as :func:`mpjax.search.step_based.make_evaluate`.

    Raises:
      ValueError: a non-positive sigma or gains that are not finite and ≥ 0, a task that does not fit.
    """
    _check_fit(task, config, horizon)
    for name, value in (("k_pos", k_pos), ("k_vel", k_vel)):
        v = np.asarray(value, np.float64)
        if v.shape not in ((), (config.n_dims,)) or not (np.all(np.isfinite(v)) and np.all(v >= 0)):
            raise ValueError(f"{name}={v.tolist()!r} must be finite, ≥ 0 and of shape () or ({config.n_dims},)")
    aux = _step_aux(config, params, k_pos, k_vel)
    return step_based.make_evaluate(task, pi2_policy(config, hold=hold), aux, sigma, horizon=horizon, mesh=mesh)


def pi2_initial_mean(config: Config, dtype: DTypeLike = jnp.float32) -> jax.Array:
    """w₀ = 0 (D·K,): the DMP learned from scratch."""
    return jnp.zeros((config.n_weights,), dtype)


def weight_bounds(config: Config, mode: str = "clip") -> base.Bounds:
    """The box of w alone, [−weight_bound, weight_bound]^{D·K} (Table 8.3), for PI²'s driver."""
    return base.make_bounds(-config.weight_bound, config.weight_bound, mode=mode, n=config.n_weights)


__all__ = [
    "CONTROLLERS",
    "OVERLAP",
    "PI2_GAINS",
    "Config",
    "Params",
    "StepAux",
    "TrackedDMPFeatures",
    "TrackedDMPPolicy",
    "TrackingParams",
    "TrackingPolicy",
    "bounds",
    "control",
    "desired_trajectory",
    "from_normalized",
    "initial_mean",
    "join",
    "make_evaluate",
    "make_pi2_evaluate",
    "make_setup",
    "pi2_initial_mean",
    "pi2_policy",
    "pi2_sigma",
    "policy",
    "policy_params",
    "rollouts",
    "search_bounds",
    "split",
    "start_posture",
    "step_aux",
    "theta_box",
    "theta_layout",
    "to_normalized",
    "weight_bounds",
]
