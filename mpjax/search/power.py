"""PoWER: policy learning by weighting exploration with the returns (Kober & Peters 2010), step-based.

Thesis Ch. 9 Sec. 9.2.2 (spec §1.2.2): an MC-EM method on parameter noise (Eq. 9.3) whose
update weights the exploration with the reward-to-go, Δw = E[Σ_t S(R_t, t) ε_{w_t}]; it has no
learning rate and needs positive rewards ("PoWER restricts the reward function"). Like RWR
it is an M-projection (thesis Sec. 10.3.1). The simplified update (W = I, constant
exploration, with importance sampling; Kober & Peters 2010):

  w ← w + Σ_{i∈B} Σ_t Q_{i,t} (θ_{i,t} − w) / Σ_{i∈B} Σ_t Q_{i,t}
    = Σ_{i∈B} Σ_t Q_{i,t} θ_{i,t} / Σ_{i∈B} Σ_t Q_{i,t}

Notation: θ_{i,t} = w_i + ε_{w,t}^i the parameters rollout i explored at step t (w_i its mean);
S_{i,t} its cost-to-go; Q_{i,t} > 0 the transformed reward-to-go; B the rollouts used.

**Importance sampling** (Kober & Peters 2010): the update uses the B = ``n_best``
best rollouts of the current iteration and the ones kept from previous iterations, ranked by
episode cost; they are kept in a fixed-size buffer in the State (θ (B, T, P), S (B, T),
mask (B, T), cost (B,), valid (B,)), so a good old rollout keeps pulling until better ones
replace it. The explored θ is stored, not the noise: θ − w is the noise relative to the
current mean.

**Reward transform** (**chosen**; the thesis only says rewards must be positive): the
cost-to-go is turned into an improper probability

  Q_{i,t} = exp(−β (S_{i,t} − min_{j∈B} S_{j,t}) / s),   s = max_t (max_{j∈B} S_{j,t} − min_{j∈B} S_{j,t})

— shifted per step (so the best rollout from step t on weighs 1) and scaled by the largest
range over the steps (one scale for the whole episode, so steps whose cost-to-go barely
differs between rollouts give nearly uniform weights instead of amplified noise). It is
invariant to shifts and scales of the cost; β = 10 by default.

Choices (**chosen**): W = I (the simplified PoWER; the basis-weighted W_t = φ_t φ_tᵀ /
(φ_tᵀ Σ φ_t) is not implemented); ``Config.horizon`` T fixes the buffer; defaults E = 10
rollouts, B = 10. Masked (not executed) steps have Q = 0; the record is sanitised by
:func:`mpjax.search.step_based.prepare` (counted as ``nonfinite``); rollouts with a
non-finite cost are never kept in the buffer nor used in the update. Parameter noise
(``step_based.dmp_policy(noise="parameter")``) is what PoWER is defined for; with action
noise the record's noise is its minimum-norm parameter image.

References: J. Kober, J. Peters (2010), Policy search for motor primitives in robotics,
Machine Learning 84 (NIPS 2008); thesis Ch. 9 Sec. 9.2.2 and Ch. 10 Sec. 10.3.1.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax.typing import ArrayLike

from mpjax._struct import config_dataclass, pytree_dataclass
from mpjax.search import _common, base, step_based
from mpjax.types import Key, Metrics

NAME = "power"


@config_dataclass
class Config:
    """Static sizes.

    Attributes:
      n: number of policy parameters P (≥ 1).
      popsize: E rollouts per iteration (≥ 1); ``None`` → 10.
      horizon: T, the rollouts' number of steps (≥ 1).
      n_best: B, rollouts used per update and kept for importance sampling (≥ 1).
    """

    n: int
    # None asks for the default λ, which __post_init__ resolves: the attribute is always an int
    popsize: int = None  # type: ignore[assignment]
    horizon: int = 100
    n_best: int = 10

    def __post_init__(self) -> None:
        _common.check_int("power.Config", "n", self.n, 1)
        if self.popsize is None:
            object.__setattr__(self, "popsize", 10)
        _common.check_int("power.Config", "popsize", self.popsize, 1)
        _common.check_int("power.Config", "horizon", self.horizon, 1)
        _common.check_int("power.Config", "n_best", self.n_best, 1)
        for name in ("n", "popsize", "horizon", "n_best"):
            object.__setattr__(self, name, int(getattr(self, name)))


@pytree_dataclass
class Params:
    """beta: β > 0 of the reward transform."""

    beta: jax.Array


@pytree_dataclass
class Buffer:
    """The B rollouts kept for importance sampling.

    Attributes:
      theta: (B, T, P) explored parameters θ_{i,t}.
      cost_to_go: (B, T) S_{i,t}.
      mask: (B, T) float 0/1.
      cost: (B,) episode costs.
      valid: (B,) bool (False for the empty slots of the first iterations).
    """

    theta: jax.Array
    cost_to_go: jax.Array
    mask: jax.Array
    cost: jax.Array
    valid: jax.Array


@pytree_dataclass
class State:
    """mean (P,) w; buffer: :class:`Buffer`; generation () int32."""

    mean: jax.Array
    buffer: Buffer
    generation: jax.Array


def default_params(config: Config, **overrides: ArrayLike) -> Params:
    """β = 10."""
    del config
    return base.params_with(Params(beta=_common.scalar(10.0)), **overrides)


def start(key: Key, mean: jax.Array, config: Config, params: Params) -> State:
    """w = ``mean`` (P,), an empty buffer.

    Raises:
      ValueError: ``mean`` not (P,) or a concrete β that is not positive.
    """
    del key
    _common.check_positive("params.beta", params.beta)
    dtype = mean.dtype
    b, t, p = config.n_best, config.horizon, config.n
    buffer = Buffer(
        theta=jnp.zeros((b, t, p), dtype),
        cost_to_go=jnp.zeros((b, t), dtype),
        mask=jnp.zeros((b, t), dtype),
        cost=jnp.zeros((b,), dtype),
        valid=jnp.zeros((b,), bool),
    )
    return State(mean=mean, buffer=buffer, generation=jnp.zeros((), jnp.int32))


def ask(key: Key, state: State, config: Config, params: Params) -> tuple[jax.Array, State]:
    """The mean w once per rollout (parameter noise is drawn inside the rollouts). Returns ((E, P), state)."""
    del key, params
    return step_based.replicate(state.mean, config.popsize), state


def transformed_rewards(cost_to_go: jax.Array, mask: jax.Array, beta: jax.Array) -> jax.Array:
    """Q_{i,t} of cost-to-go (B, T) over the masked entries (module docstring). Returns (B, T)."""
    m = mask > 0
    shifted, span = _common.minmax_scale(cost_to_go, axis=0, mask=m)
    scale = jnp.max(span)
    scale = jnp.where(scale > 0, scale, 1.0)
    return jnp.where(m, jnp.exp(-beta * shifted / scale), 0.0)


def update(
    state: State, samples: jax.Array, prep: step_based.Prepared, config: Config, p: Params
) -> tuple[State, Metrics]:
    """One PoWER update with importance sampling (module docstring).

    Args:
      samples: (E, P) the w of each rollout (θ_{i,t} = samples_i + noise_{i,t}).
      prep: the E rollouts' record (T = ``config.horizon``), validated and sanitised
        (:func:`~mpjax.search.step_based.prepare`).

    Returns:
      (state, metrics ``step_norm`` (‖Δw‖), ``buffer_best`` (best kept cost), ``cost_mean``
      (sanitised, this iteration)).
    """
    dtype = state.mean.dtype
    buf = state.buffer
    theta_new = samples.astype(dtype)[:, None, :] + prep.noise
    theta = jnp.concatenate([buf.theta, theta_new])
    cost_to_go = jnp.concatenate([buf.cost_to_go, prep.cost_to_go])
    mask = jnp.concatenate([buf.mask, prep.mask])
    cost = jnp.concatenate([buf.cost, prep.cost])
    valid = jnp.concatenate([buf.valid, prep.finite])  # non-finite rollouts are never kept
    # the best B of the kept and the new rollouts (importance sampling; empty slots rank last)
    rank_key = jnp.where(valid, cost, jnp.inf)
    chosen = jnp.argsort(rank_key, stable=True)[: config.n_best]
    kept = Buffer(
        theta=theta[chosen],
        cost_to_go=cost_to_go[chosen],
        mask=mask[chosen] * valid[chosen, None].astype(dtype),
        cost=cost[chosen],
        valid=valid[chosen],
    )
    q = transformed_rewards(kept.cost_to_go, kept.mask, p.beta)  # (B, T)
    total = jnp.sum(q)
    weighted = jnp.einsum("bt,btp->p", q, kept.theta) / jnp.where(total > 0, total, 1.0)
    mean = jnp.where(total > 0, weighted, state.mean)  # PoWER with W = I (thesis Sec. 9.2.2)
    mean = jnp.where(jnp.all(jnp.isfinite(mean)), mean, state.mean)
    new = State(mean=mean, buffer=kept, generation=state.generation)  # advanced by base.Method.tell
    metrics = dict(
        step_norm=jnp.linalg.norm(mean - state.mean),
        buffer_best=kept.cost[0],
        cost_mean=jnp.mean(prep.cost),
    )
    return new, metrics


def center(state: State) -> jax.Array:
    """The policy parameters w (P,)."""
    return state.mean


METHOD = base.register(
    base.Method(
        name=NAME,
        config=Config,
        default_params=default_params,
        start=start,
        ask=ask,
        update=update,
        center=center,
        evaluation=base.Evaluation.ROLLOUTS,
        prepare=step_based.prepare_for,
    )
)
init, tell = METHOD.init, METHOD.tell
