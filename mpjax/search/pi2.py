"""PI²: policy improvement with path integrals (Theodorou, Buchli & Schaal 2010), step-based.

Thesis Ch. 9 Sec. 9.2.2 (spec §1.2.2): a path-integral method on parameter noise (Eq. 9.3),
Δw = E[Σ_t S(R_t, t) ε_{w_t}] with a per-time-step weighting that differs from PoWER's; no
learning rate.

Notation: E rollouts; S_{i,t} the cost-to-go of rollout i from step t; ε_{i,t} (P,) its
parameter noise; F_{i,t} (A, P) its features (for a DMP the basis-function rows g_t); T steps.

  P_{i,t} = exp(−h (S_{i,t} − min_j S_{j,t}) / (max_j S_{j,t} − min_j S_{j,t})) / Σ_k (same)   (softmax, λ = range/h)
  M_{i,t} = F_{i,t}ᵀ (F_{i,t} F_{i,t}ᵀ)⁻¹ F_{i,t}           (projection onto the features' row space, R = I)
  δw_t = Σ_i P_{i,t} M_{i,t} ε_{i,t}
  δw[p] = Σ_t (T − t) a_{t,p} δw_t[p] / Σ_t (T − t) a_{t,p}   (time-weighted average)
  w ← w + δw

Theodorou et al.'s λ is set from the range of the cost-to-go at every step with the "h = 10
rule" (exp(−h (S − min S)/(max S − min S)), h = 10 by default). For a DMP the
projection with R = I is g_t g_tᵀ / (g_tᵀ g_t) per DoF, which the general form above reduces to
for block-diagonal features. The weights of the time average are their (N − i) w_{j,t_i}: the
number of steps left times the activation of parameter p at step t.

Choices (**chosen**):

* The activation a_{t,p} is the mean over the rollouts of the column norm ‖F_{i,t}[:, p]‖
  (for a DMP the normalised basis function times the phase, a/τ² · ψ_p x / Σψ; Theodorou et al.
  use the raw basis function ψ_p), masked by the executed steps.
* The cost-to-go is the task's (the record's step costs with the terminal cost); PI²'s
  quadratic control cost ½ θᵀRθ is not added — charge it in the task's reward if wanted.
* Rollouts whose step t was not executed (an episode that ended early) take no part in the
  softmax at t. ``projection=False`` uses M = I. Defaults: E = 10 rollouts, h = 10. The record
  is sanitised by :func:`mpjax.search.step_based.prepare` (``nonfinite``).

References: E. Theodorou, J. Buchli, S. Schaal (2010), A generalized path integral control
approach to reinforcement learning, JMLR 11 (and ICRA 2010); thesis Ch. 9 Sec. 9.2.2.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax.typing import ArrayLike

from mpjax._struct import config_dataclass, pytree_dataclass
from mpjax.search import _common, base, step_based
from mpjax.types import Key, Metrics

NAME = "pi2"


@config_dataclass
class Config:
    """Static sizes and switches.

    Attributes:
      n: number of policy parameters P (≥ 1).
      popsize: E rollouts per iteration (≥ 1); ``None`` → 10.
      projection: apply M_{i,t} (True) or not.
    """

    n: int
    # None asks for the default λ, which __post_init__ resolves: the attribute is always an int
    popsize: int = None  # type: ignore[assignment]
    projection: bool = True

    def __post_init__(self) -> None:
        _common.check_int("pi2.Config", "n", self.n, 1)
        if self.popsize is None:
            object.__setattr__(self, "popsize", 10)
        _common.check_int("pi2.Config", "popsize", self.popsize, 1)
        object.__setattr__(self, "n", int(self.n))
        object.__setattr__(self, "popsize", int(self.popsize))
        _common.check_bool("pi2.Config", "projection", self.projection)


@pytree_dataclass
class Params:
    """h: the sharpness h > 0 of the per-step softmax (λ = cost range / h)."""

    h: jax.Array


@pytree_dataclass
class State:
    """mean (P,) w; generation () int32."""

    mean: jax.Array
    generation: jax.Array


def default_params(config: Config, **overrides: ArrayLike) -> Params:
    """h = 10."""
    del config
    return base.params_with(Params(h=_common.scalar(10.0)), **overrides)


def start(key: Key, mean: jax.Array, config: Config, params: Params) -> State:
    """w = ``mean`` (P,).

    Raises:
      ValueError: ``mean`` not (P,) or a concrete h that is not positive.
    """
    del key
    _common.check_positive("params.h", params.h)
    return State(mean=mean, generation=jnp.zeros((), jnp.int32))


def ask(key: Key, state: State, config: Config, params: Params) -> tuple[jax.Array, State]:
    """The mean w once per rollout. Returns ((E, P), state)."""
    del key, params
    return step_based.replicate(state.mean, config.popsize), state


def probabilities(cost_to_go: jax.Array, mask: jax.Array, h: jax.Array) -> jax.Array:
    """P_{i,t}: softmax over the rollouts at each step of −h · range-normalised S (E, T). Returns (E, T)."""
    m = mask > 0
    shifted, span = _common.minmax_scale(cost_to_go, axis=0, mask=m)
    span = jnp.where(span > 0, span, 1.0)
    e = jnp.where(m, jnp.exp(-h * shifted / span), 0.0)
    total = jnp.sum(e, axis=0, keepdims=True)
    return e / jnp.where(total > 0, total, 1.0)


def project(features: jax.Array, noise: jax.Array) -> jax.Array:
    """M ε = Fᵀ (F Fᵀ)⁻¹ F ε for features (A, P) and noise (P,) (vmap for batches). Returns (P,)."""
    gram = features @ features.T
    return features.T @ jnp.linalg.solve(gram + step_based.jitter(gram), features @ noise)


def update(
    state: State, samples: jax.Array, prep: step_based.Prepared, config: Config, p: Params
) -> tuple[State, Metrics]:
    """One PI² update (module docstring).

    Args:
      samples: (E, P) the w of each rollout (checked for shape only).
      prep: the E rollouts' record, validated and sanitised (:func:`~mpjax.search.step_based.prepare`).

    Returns:
      (state, metrics ``step_norm`` (‖δw‖), ``cost_mean`` (sanitised)).
    """
    dtype = state.mean.dtype
    prob = probabilities(prep.cost_to_go, prep.mask, p.h)  # (E, T)
    eps = jax.vmap(jax.vmap(project))(prep.features, prep.noise) if config.projection else prep.noise  # M_{i,t} ε_{i,t}
    dw_t = jnp.einsum("et,etp->tp", prob, eps)  # (T, P)
    horizon = prep.mask.shape[1]
    remaining = (horizon - jnp.arange(horizon)).astype(dtype)  # N − i
    active = jnp.sum(prep.mask, axis=0) > 0  # steps that some rollout executed
    activation = jnp.sum(jnp.linalg.norm(prep.features, axis=2) * prep.mask[..., None], axis=0)
    activation = activation / jnp.maximum(jnp.sum(prep.mask, axis=0), 1.0)[:, None]  # (T, P)
    tw = remaining[:, None] * activation * active[:, None]
    den = jnp.sum(tw, axis=0)
    dw = jnp.where(den > 0, jnp.sum(tw * dw_t, axis=0) / jnp.where(den > 0, den, 1.0), 0.0)
    dw = _common.finite_or_zero(dw)
    new = State(mean=state.mean + dw, generation=state.generation)  # advanced by base.Method.tell
    return new, dict(step_norm=jnp.linalg.norm(dw), cost_mean=jnp.mean(prep.cost))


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
