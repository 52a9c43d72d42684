"""Step-based policy search: linear-Gaussian policies, their rollout record, shared pieces.

The step-based methods of thesis Ch. 9 §9.2 (REINFORCE, eNAC, PoWER, PI²) explore at every
time step and learn from what the exploration did at each step. They need policies that
are **linear in the parameters** w, which among the movement representations only DMPs are
(thesis Sec. 9.2): the desired acceleration ÿ = Φ(x) w + k of :func:`mpjax.primitives.dmp.features`.

Notation: E episodes of one iteration, T steps, A action size, P = n parameters.

  F_t (A, P)   features at step t: the mean action is F_t w + k_t (for a DMP with D DoFs and K
               basis functions A = D, P = D·K, F_t block-diagonal with the rows Φ_d(x_t))
  action noise (Eq. 9.2):     a_t = F_t w + k_t + ε_{a,t},   ε_a ~ N(0, diag σ_a²)  (σ_a (A,))
  parameter noise (Eq. 9.3):  a_t = F_t (w + ε_{w,t}) + k_t,  ε_w ~ N(0, diag σ_w²)  (σ_w (P,))
  c_t          cost of step t (c_t = −r_t of the task); C = Σ_t c_t + terminal cost
  S_t          cost-to-go Σ_{j≥t} c_j + terminal cost (the thesis' reward-to-go R_t, negated)

**The record** (:class:`StepRollouts`, what a step-based ``tell`` consumes): per step the
features F_t, the exploration in parameter space, the gradient of log π(a_t | s_t; w), the
step cost and a validity mask, and per episode the cost. It is produced by the rollout engine
(:func:`mpjax.rollout.rollout_batch` with ``record="full"``): :class:`LinearGaussianPolicy`
returns these per-step quantities as ``extras`` and :func:`from_trajectory` assembles them.

Semantics (**chosen** where the texts are silent):

* ``grad_log`` is ∇_w log π(a_t | s_t; w) per step (Williams 1992): for action noise
  F_tᵀ Σ_a⁻¹ ε_{a,t}; for per-step parameter noise, whose action distribution is
  N(F_t w + k_t, F_t Σ_w F_tᵀ) (Eq. 9.3), F_tᵀ (F_t Σ_w F_tᵀ)⁻¹ F_t ε_{w,t}. With
  ``hold="episode"`` (one ε_w for the whole episode, below) the episode's likelihood is that of
  w + ε_w ~ N(w, Σ_w), so Σ_w⁻¹ ε_w is recorded at t = 0 and zero afterwards; Σ_t grad_log is
  then the exact gradient of the episode's log-likelihood in both cases.
* ``noise`` is the exploration ε_{w,t} in parameter space (what PoWER and PI² average). For
  action noise it is the minimum-norm parameter perturbation F_t⁺ ε_{a,t} that produces the
  same action; it is unbounded where F_t → 0 (the end of a DMP), so PoWER and PI² are meant
  for parameter noise, as in the texts (Sec. 9.2.2).
* ``hold``: the thesis writes ε_{w,t} per step (Eq. 9.3). A DMP low-pass filters white
  per-step parameter noise into little exploration of the trajectory, so PoWER and PI² are
  commonly run with ε drawn once per rollout; ``hold="episode"`` does that (parameter noise
  only, the default of :func:`dmp_policy`), ``hold="step"`` is Eq. 9.3 as written.
* ``step_costs`` are the task's per-step costs −r_t with the terminal cost added to the last
  executed step, so Σ_t step_costs = C for a finite episode. ``mask`` marks the executed
  steps (t < length). ``cost`` is the episode cost −return (+inf for a non-finite episode).
* :func:`prepare` (used by every step-based ``tell``) makes the record safe: the episode costs
  are sanitised (:func:`mpjax.search.base.sanitize`: non-finite → worst + 1, counted), the
  cost-to-go is S_t = C − Σ_{j<t} c_j computed from the **sanitised** C, so S_0 = C always
  (a bounds penalty or the sanitising reaches every step; a non-finite episode has S_t = its
  sanitised cost at every step), and non-finite per-step entries are zeroed and masked.

Use: ``base.run(method, make_evaluate(task, dmp_policy(cfg), dmp_params, sigma), key, w0, ...)``
with ``maximize=False`` (the record already holds costs). A step-based ``ask`` returns the
current mean w replicated (E, P) as its "samples"; the noise is drawn inside the rollout: per
step from the engine's policy key, per episode
from a key carried in the policy's parameters (:func:`make_evaluate` splits one per episode
from the evaluation key), so a rollout's random numbers depend only on its keys.

The plant of :class:`DMPFeatures` is the DMP itself: the observation's first 2D entries are
[y (D,), ẏ (D,)] and the action is the acceleration ÿ (D,) (a double integrator, as the
via-point task of thesis Ch. 8, ``tasks/via_point.py``), with ``t · dmp.dt`` the time; a robot
that tracks the DMP through a controller would carry the DMP state in the task instead.

References: R. J. Williams (1992), simple statistical gradient-following algorithms;
J. Peters, S. Schaal (2008), Reinforcement learning of motor skills with policy gradients;
J. Kober, J. Peters (2010), Policy search for motor primitives in robotics; E. Theodorou,
J. Buchli, S. Schaal (2010), A generalized path integral control approach to RL.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
from jax.typing import ArrayLike, DTypeLike

from mpjax import rollout as ro
from mpjax._struct import config_dataclass, pytree_dataclass
from mpjax.primitives import dmp
from mpjax.search import _common, base
from mpjax.types import Key, PyTree, Task, Trajectory

NOISE_MODELS = ("action", "parameter", "none")
HOLDS = ("step", "episode")
EXTRAS = ("features", "noise", "grad_log")


@pytree_dataclass
class StepRollouts:
    """The record of E rollouts of a linear-Gaussian policy (module docstring).

    Attributes:
      features: (E, T, A, P) F_t, the Jacobian of the mean action with respect to w.
      noise: (E, T, P) exploration in parameter space ε_{w,t}.
      grad_log: (E, T, P) ∇_w log π(a_t | s_t; w).
      step_costs: (E, T) per-step costs c_t (terminal cost in the last executed step).
      mask: (E, T) bool, executed steps.
      cost: (E,) episode costs C (what the drivers sanitise and rank).
    """

    features: jax.Array
    noise: jax.Array
    grad_log: jax.Array
    step_costs: jax.Array
    mask: jax.Array
    cost: jax.Array


@pytree_dataclass
class PolicyParams:
    """Parameters of one episode of a :class:`LinearGaussianPolicy` (batched: a leading E axis).

    Attributes:
      weights: (P,) w.
      sigma: exploration standard deviations: (A,) for action noise, (P,) for parameter noise
        (ignored with ``noise="none"``).
      key: PRNG key of the episode's held noise (``hold="episode"``).
      aux: the feature function's data (for :class:`DMPFeatures` the :class:`~mpjax.primitives.dmp.Params`
        whose start, goal, τ and amplitude the DMP uses; its weights are ignored).
    """

    weights: jax.Array
    sigma: jax.Array
    key: jax.Array
    aux: PyTree


@config_dataclass
class DMPFeatures:
    """F_t, k_t of a DMP's desired acceleration ÿ = Φ(x) w + k (:func:`mpjax.primitives.dmp.features`).

    ``features(aux, obs, t)`` with aux a :class:`~mpjax.primitives.dmp.Params`, obs whose first
    2D entries are [y, ẏ], t the step index (time t·Δt, Δt = ``config.dt``, phase
    x = exp(−α_x t Δt / τ)). Returns F (D, D·K), block-diagonal with the rows Φ_d (the layout of
    :func:`mpjax.primitives.dmp.to_vector`: w[d·K + i] = weights[d, i]), and k (D,).
    """

    config: dmp.Config

    @property
    def n_params(self) -> int:
        return self.config.n_dims * self.config.n_basis

    def check_task(self, task: Task) -> None:
        d, spec = self.config.n_dims, task.spec
        if spec.action_dim != d or spec.obs_dim < 2 * d:
            raise ValueError(
                f"DMPFeatures with n_dims={d} needs a task with action_dim={d} (ÿ) and an observation "
                f"[y, ẏ, ...] of at least {2 * d} entries; task {spec.name!r} has action_dim={spec.action_dim}, "
                f"obs_dim={spec.obs_dim}"
            )
        if abs(spec.dt - self.config.dt) > 1e-12 * max(1.0, spec.dt):
            raise ValueError(f"dmp.Config.dt={self.config.dt!r} must equal the task's dt={spec.dt!r}")

    def __call__(self, aux: dmp.Params, obs: jax.Array, t: jax.Array) -> tuple[jax.Array, jax.Array]:
        cfg = self.config
        d = cfg.n_dims
        dtype = obs.dtype
        y, yd = obs[:d], obs[d : 2 * d]
        time = t.astype(dtype) * cfg.dt
        x = dmp.forcing_phase(cfg, aux.tau, time)  # the phase the rollout's forcing term sees
        phi, k = dmp.features(cfg, aux, y, aux.tau * yd, x)  # ÿ = Φ w + k (thesis Ch. 5)
        block = jnp.eye(d, dtype=dtype)[:, :, None] * phi[:, None, :]  # (D, D, K), δ_{dd'} Φ_d
        return block.reshape(d, d * cfg.n_basis), k


def identity_features(aux: Any, obs: jax.Array, t: jax.Array) -> tuple[jax.Array, jax.Array]:
    """F = I, k = 0 with P = A = ``aux.shape[0]`` (aux: an array (A,)): a = w (+ noise).

    The linear-Gaussian policy of a one-shot (bandit) problem; used by the tests.
    """
    return jnp.eye(aux.shape[0], dtype=obs.dtype), jnp.zeros(aux.shape, obs.dtype)


@config_dataclass
class LinearFeedbackFeatures:
    """F_t = I_A ⊗ [o_tᵀ, 1] (A, A·(O + 1)), k_t = 0: linear feedback a = K o + k as a
    linear-Gaussian policy, w = [K_1, k_1, …, K_A, k_A] (row a of K (O,), then k_a).

    Attributes:
      obs_dim, action_dim: O and A of the task (checked by ``check_task``).
    """

    obs_dim: int
    action_dim: int

    @property
    def n_params(self) -> int:
        return self.action_dim * (self.obs_dim + 1)

    def check_task(self, task: Task) -> None:
        spec = task.spec
        if (spec.obs_dim, spec.action_dim) != (self.obs_dim, self.action_dim):
            raise ValueError(
                f"LinearFeedbackFeatures(obs_dim={self.obs_dim}, action_dim={self.action_dim}) does not fit task "
                f"{spec.name!r} (obs_dim={spec.obs_dim}, action_dim={spec.action_dim})"
            )

    def __call__(self, aux: Any, obs: jax.Array, t: jax.Array) -> tuple[jax.Array, jax.Array]:
        row = jnp.concatenate([obs, jnp.ones((1,), obs.dtype)])  # [o, 1]
        eye = jnp.eye(self.action_dim, dtype=obs.dtype)
        return jnp.kron(eye, row[None, :]), jnp.zeros((self.action_dim,), obs.dtype)


@config_dataclass
class LinearGaussianPolicy:
    """a_t = F_t w + k_t + ε_a (Eq. 9.2) or F_t (w + ε_w) + k_t (Eq. 9.3); a rollout-engine policy.

    Attributes:
      features: ``features(aux, obs (O,), t ()) -> (F (A, P), k (A,))``; hashable and stable
        (a module-level function or a frozen dataclass such as :class:`DMPFeatures`).
      noise: ``"action"``, ``"parameter"`` or ``"none"`` (the deterministic policy F w + k).
      hold: ``"step"`` (fresh noise every step) or ``"episode"`` (one ε_w per episode;
        parameter noise only).

    Called as ``policy(params: PolicyParams, obs, t, key) -> (action (A,), extras)`` with extras
    ``features`` (A, P), ``noise`` (P,), ``grad_log`` (P,) (none for ``noise="none"``).
    """

    features: Callable[..., tuple[jax.Array, jax.Array]]
    noise: str = "action"
    hold: str = "step"

    def __post_init__(self) -> None:
        _common.check_choice("LinearGaussianPolicy", "noise", self.noise, NOISE_MODELS)
        _common.check_choice("LinearGaussianPolicy", "hold", self.hold, HOLDS)
        if self.hold == "episode" and self.noise == "action":
            raise ValueError(
                "LinearGaussianPolicy.hold='episode' needs noise='parameter': an action offset held over the "
                "episode has no per-step Gaussian likelihood (use hold='step' for action noise)"
            )

    def __call__(
        self, params: PolicyParams, obs: jax.Array, t: jax.Array, key: Key
    ) -> jax.Array | tuple[jax.Array, dict[str, jax.Array]]:
        feats, offset = self.features(params.aux, obs, t)
        w = params.weights.astype(feats.dtype)
        a_dim, p_dim = feats.shape
        if w.shape != (p_dim,):
            raise ValueError(f"policy weights have shape {w.shape}; the features need ({p_dim},)")
        mean = feats @ w + offset
        if self.noise == "none":
            return mean
        sigma = params.sigma.astype(feats.dtype)
        var = sigma**2
        if self.noise == "action":
            if sigma.shape != (a_dim,):
                raise ValueError(f"action-noise sigma has shape {sigma.shape}; expected (A={a_dim},)")
            eps_a = sigma * jax.random.normal(key, (a_dim,), feats.dtype)  # Eq. 9.2
            grad_log = feats.T @ (eps_a / var)  # ∇_w log N(a | F w + k, Σ_a)
            gram = feats @ feats.T
            noise = feats.T @ jnp.linalg.solve(gram + jitter(gram), eps_a)  # F⁺ ε_a
            return mean + eps_a, dict(features=feats, noise=noise, grad_log=grad_log)
        if sigma.shape != (p_dim,):
            raise ValueError(f"parameter-noise sigma has shape {sigma.shape}; expected (P={p_dim},)")
        if self.hold == "episode":
            eps_w = sigma * jax.random.normal(params.key, (p_dim,), feats.dtype)
            grad_log = jnp.where(t == 0, eps_w / var, 0.0)  # ∇_w log N(w + ε | w, Σ_w), once
        else:
            eps_w = sigma * jax.random.normal(key, (p_dim,), feats.dtype)
            cov = (feats * var[None, :]) @ feats.T  # F Σ_w Fᵀ (Eq. 9.3)
            grad_log = feats.T @ jnp.linalg.solve(cov + jitter(cov), feats @ eps_w)
        return mean + feats @ eps_w, dict(features=feats, noise=eps_w, grad_log=grad_log)


def jitter(gram: jax.Array) -> jax.Array:
    """A tiny ridge (A, A) that keeps a Gram matrix invertible where the features vanish."""
    eps = jnp.finfo(gram.dtype).eps
    scale = jnp.trace(gram) / gram.shape[0]
    return (eps * scale + jnp.finfo(gram.dtype).tiny / eps) * jnp.eye(gram.shape[0], dtype=gram.dtype)


def dmp_policy(config: dmp.Config, noise: str = "parameter", hold: str = "episode") -> LinearGaussianPolicy:
    """The DMP-feature policy ÿ = Φ(x)(w + ε_w) + k or Φ(x) w + k + ε_a (module docstring).

    Args:
      config: the DMP's static description (its ``dt`` must be the task's).
      noise: ``"parameter"`` (Eq. 9.3: PoWER, PI²), ``"action"`` (Eq. 9.2: REINFORCE, eNAC) or ``"none"``.
      hold: ``"episode"`` or ``"step"`` (parameter noise); action noise needs ``"step"``.
    """
    if not isinstance(config, dmp.Config):
        raise ValueError(f"config={config!r} must be a dmp.Config")
    return LinearGaussianPolicy(features=DMPFeatures(config), noise=noise, hold=hold)


def from_trajectory(traj: Trajectory) -> StepRollouts:
    """Assemble a :class:`StepRollouts` from a batched ``record="full"`` rollout of a
    :class:`LinearGaussianPolicy` (leaves (E, T, ...); extras ``features``, ``noise``, ``grad_log``).

    Raises:
      ValueError: a summary trajectory or missing extras.
    """
    if traj.rewards is None:
        raise ValueError("from_trajectory needs a rollout with record='full'")
    missing = [name for name in EXTRAS if name not in traj.extras]
    if missing:
        raise ValueError(f"trajectory extras lack {missing}; roll out a LinearGaussianPolicy with noise")
    if traj.rewards.ndim != 2:
        raise ValueError(f"trajectory rewards have shape {traj.rewards.shape}; expected a batch (E, T)")
    horizon = traj.rewards.shape[1]
    steps = jnp.arange(horizon, dtype=jnp.int32)
    mask = steps[None, :] < traj.length[:, None]
    last = steps[None, :] == (traj.length[:, None] - 1)
    step_costs = -traj.rewards - jnp.where(last, traj.terminal_reward[:, None], 0.0)
    return StepRollouts(
        features=traj.extras["features"],
        noise=traj.extras["noise"],
        grad_log=traj.extras["grad_log"],
        step_costs=step_costs,
        mask=mask,
        cost=-traj.episode_return,
    )


def _check_policy(task: Task, policy: LinearGaussianPolicy) -> None:
    if not isinstance(policy, LinearGaussianPolicy):
        raise ValueError(f"policy={policy!r} must be a LinearGaussianPolicy (see dmp_policy)")
    check = getattr(policy.features, "check_task", None)
    if check is not None:
        check(task)


def _batched_params(samples: jax.Array, sigma: jax.Array, keys: jax.Array, aux: PyTree) -> PolicyParams:
    e = samples.shape[0]
    broadcast = lambda x: jnp.broadcast_to(jnp.asarray(x), (e, *jnp.shape(x)))  # noqa: E731
    return PolicyParams(weights=samples, sigma=broadcast(sigma), key=keys, aux=jax.tree.map(broadcast, aux))


def make_evaluate(
    task: Task,
    policy: LinearGaussianPolicy,
    aux: PyTree,
    sigma: ArrayLike,
    *,
    horizon: int | None = None,
    mesh: Any = None,
) -> Callable[[Key, jax.Array], StepRollouts]:
    """``evaluate(key, samples (E, P)) -> StepRollouts`` for :func:`mpjax.search.base.run`.

    Each row of ``samples`` is the w of one episode (the step-based methods ask for the mean
    E times); the noise is drawn inside the rollout (module docstring).

    Args:
      task: the task (its action is the policy's action; rewards are negated into costs).
      policy: a noisy :class:`LinearGaussianPolicy`, e.g. :func:`dmp_policy`.
      aux: the feature function's data (a dmp.Params for a DMP policy).
      sigma: exploration standard deviation, scalar or (A,) (action noise) / (P,) (parameter
        noise), positive.
      horizon: steps per episode (the task's by default).
      mesh: passed to :func:`mpjax.rollout.rollout_batch` (default None: inside a learner's
        ``lax.scan`` the enclosing jit places the batch).

    Raises:
      ValueError: a policy without noise, a task that does not fit the features, or a
        non-positive ``sigma``.
    """
    _check_policy(task, policy)
    if policy.noise == "none":
        raise ValueError("make_evaluate needs a noisy policy (noise='action' or 'parameter'); see make_fitness")
    _common.check_positive("sigma", sigma)
    sigma = jnp.asarray(sigma, task.action_low.dtype)
    if sigma.ndim > 1:
        raise ValueError(f"sigma has shape {sigma.shape}; expected a scalar or a vector")

    def evaluate(key: Key, samples: jax.Array) -> StepRollouts:
        e = samples.shape[0]
        episode_key, noise_key = jax.random.split(key)
        size = task.spec.action_dim if policy.noise == "action" else samples.shape[1]
        scale = jnp.broadcast_to(sigma, (size,)) if sigma.ndim == 0 else sigma
        params = _batched_params(samples, scale, jax.random.split(noise_key, e), aux)
        traj = ro.rollout_batch(
            ro.episode_keys(episode_key, e),
            task,
            policy,
            params,
            params_batched=True,
            horizon=horizon,
            record="full",
            mesh=mesh,
        )
        return from_trajectory(traj)

    return evaluate


def make_rollouts(
    task: Task,
    policy: LinearGaussianPolicy,
    aux: PyTree,
    *,
    horizon: int | None = None,
    mesh: Any = None,
    record: ro.Record = "full",
) -> Callable[[Key, jax.Array], Trajectory]:
    """``rollouts(key, samples (λ, P)) -> Trajectory (λ, …)``: one rollout per sample of the
    deterministic policy F w + k (the episodes :func:`make_fitness` scores; the key only drives
    the task's own randomness)."""
    _check_policy(task, policy)
    policy = dataclasses.replace(policy, noise="none", hold="step")

    def rollouts(key: Key, samples: jax.Array) -> Trajectory:
        lam = samples.shape[0]
        params = _batched_params(samples, jnp.zeros((), samples.dtype), jax.random.split(key, lam), aux)
        return ro.rollout_batch(
            ro.episode_keys(key, lam),
            task,
            policy,
            params,
            params_batched=True,
            horizon=horizon,
            record=record,
            mesh=mesh,
        )

    return rollouts


def make_fitness(
    task: Task, policy: LinearGaussianPolicy, aux: PyTree, *, horizon: int | None = None, mesh: Any = None
) -> Callable[[Key, jax.Array], jax.Array]:
    """``fitness(key, samples (λ, P)) -> costs (λ,)`` of the deterministic policy F w + k.

    The episode-based evaluation of the same policy class: one noise-free rollout per sample
    (:func:`make_rollouts`), cost = −return (+inf when non-finite).
    """
    rollouts = make_rollouts(task, policy, aux, horizon=horizon, mesh=mesh, record="summary")
    return lambda key, samples: -rollouts(key, samples).episode_return


# ---------------------------------------------------------------------------------------------
# What every step-based tell does first


@pytree_dataclass
class Prepared:
    """A validated, sanitised :class:`StepRollouts` (all entries finite).

    Attributes:
      cost: (E,) sanitised episode costs C.
      cost_to_go: (E, T) S_t = C − Σ_{j<t} c_j.
      mask: (E, T) float 0/1, executed steps of finite episodes' finite entries.
      features: (E, T, A, P), noise: (E, T, P), grad_log: (E, T, P), zero where masked.
      finite: (E,) bool, episodes whose cost was finite.
      nonfinite: () int32, number of non-finite episode costs.
    """

    cost: jax.Array
    cost_to_go: jax.Array
    mask: jax.Array
    features: jax.Array
    noise: jax.Array
    grad_log: jax.Array
    finite: jax.Array
    nonfinite: jax.Array


def check_record(record: Any, popsize: int, n: int, horizon: int | None = None) -> None:
    """``ValueError`` unless ``record`` is a :class:`StepRollouts` of E = popsize episodes and P = n."""
    if not isinstance(record, StepRollouts):
        raise ValueError(f"evaluation must be a step_based.StepRollouts; got {type(record).__name__}")
    e, t = tuple(record.step_costs.shape) if record.step_costs.ndim == 2 else (None, None)
    if e is None:
        raise ValueError(f"StepRollouts.step_costs has shape {tuple(record.step_costs.shape)}; expected (E, T)")
    if horizon is not None and t != horizon:
        raise ValueError(f"StepRollouts have T={t} steps; the method's Config.horizon={horizon}")
    expected = {
        "features": None,
        "noise": (popsize, t, n),
        "grad_log": (popsize, t, n),
        "step_costs": (popsize, t),
        "mask": (popsize, t),
        "cost": (popsize,),
    }
    for name, shape in expected.items():
        got = tuple(getattr(record, name).shape)
        want: object = shape
        if name == "features":
            ok = len(got) == 4 and got[:2] == (popsize, t) and got[3] == n
            want = f"(popsize={popsize}, T={t}, A, n={n})"
        else:
            ok = got == shape
        if not ok:
            raise ValueError(f"StepRollouts.{name} has shape {got}; expected {want}")


def prepare(record: StepRollouts, popsize: int, n: int, dtype: DTypeLike, horizon: int | None = None) -> Prepared:
    """Validate and sanitise a record (module docstring); returns :class:`Prepared`."""
    check_record(record, popsize, n, horizon)
    cost, nonfinite = base.sanitize(record.cost.astype(dtype))
    good = jnp.isfinite(record.cost)[:, None]
    c = jnp.where(record.mask & good, _common.finite_or_zero(record.step_costs.astype(dtype)), 0.0)
    incurred = jnp.cumsum(c, axis=1) - c  # Σ_{j<t} c_j
    cost_to_go = cost[:, None] - incurred
    noise = record.noise.astype(dtype)
    grad = record.grad_log.astype(dtype)
    feats = record.features.astype(dtype)
    finite = (
        jnp.all(jnp.isfinite(noise), axis=-1)
        & jnp.all(jnp.isfinite(grad), axis=-1)
        & jnp.all(jnp.isfinite(feats), axis=(-2, -1))
    )
    valid = record.mask & finite
    m = valid.astype(dtype)
    return Prepared(
        cost=cost,
        cost_to_go=cost_to_go,
        mask=m,
        features=jnp.where(valid[..., None, None], feats, 0.0),
        noise=jnp.where(valid[..., None], noise, 0.0),
        grad_log=jnp.where(valid[..., None], grad, 0.0),
        finite=good[:, 0],
        nonfinite=nonfinite,
    )


def prepare_for(record: StepRollouts, config: Any, dtype: DTypeLike) -> Prepared:
    """:func:`prepare` for a method whose Config has ``popsize`` (E) and ``n`` (P): what
    :class:`mpjax.search.base.Method` calls as ``prepare`` (PoWER also checks its horizon)."""
    return prepare(record, config.popsize, config.n, dtype, horizon=getattr(config, "horizon", None))


def replicate(state_mean: jax.Array, popsize: int) -> jax.Array:
    """The step-based ``ask``: the current mean w, once per episode, (E, P)."""
    return jnp.broadcast_to(state_mean, (popsize, state_mean.shape[0]))


def check_popsize(where: str, popsize: Any, minimum: int = 2) -> None:
    _common.check_int(where, "popsize", popsize, minimum)


__all__ = [
    "HOLDS",
    "NOISE_MODELS",
    "DMPFeatures",
    "LinearFeedbackFeatures",
    "LinearGaussianPolicy",
    "PolicyParams",
    "Prepared",
    "StepRollouts",
    "check_record",
    "dmp_policy",
    "from_trajectory",
    "identity_features",
    "make_evaluate",
    "make_fitness",
    "make_rollouts",
    "prepare",
    "prepare_for",
    "replicate",
]
