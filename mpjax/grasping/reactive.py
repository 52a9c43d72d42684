r"""The reactive DMP grasp controller's pieces (Kroemer, Detry, Piater, Peters 2010, Sec. 3):
task frame, robust amplitude, phase-gated strength, preshape from edge features, detractor fields.

Spec ``grasping_cgb_reactive.md`` §3.3–§3.5 and §4 (the [P] defaults). Every function is a pure
single-instance JAX function (vmap it over edgels' owners, fingers, attempts); the edge features
come as fixed-capacity arrays with a ``valid`` mask (positions v (E, 3), unit directions e (E, 3)).

Notation (metres, radians, seconds):

  s, g ∈ ℝ³       reach start and goal (hand position);  a ∈ ℝ³ the goal pose's approach direction
  R = [x_p y_p z_p] the task frame (world = R ξ, ξ = Rᵀ world):
                  x_p = −a,  y_p = ((g − s) − x_p x_pᵀ(g − s)) / ‖·‖,  z_p = x_p × y_p   (§3.4a)
  y0, g, y0_T, g_T start and goal of one 1-D DMP, and of the demonstration it was trained on
  a = |η (g − y0) + (1 − η)(g_T − y0_T)|, η ∈ [0, 1]   the robust amplitude (§3.4b; η = 0.25)
  x ∈ (0, 1]      the shared DMP phase, τ ẋ = −α_x x
  s(x) = Σ_i ψ_i(x) w_i x / Σ_i ψ_i(x)                  phase-gated strength (§3.5), weights fit
                  to a target profile over the movement's normalised time t/τ
  r_i = exp(−(v_i − p)ᵀ diag(h) (v_i − p))             relevance of edgel i to the point p
  NW(c) = Σ_i r_i c_i / Σ_j r_j                        the Nadaraya–Watson blend over valid edgels

Detractors (§3.5), returned as **accelerations** to add to the DMP's ÿ (the paper's −τ⁻² u_a with
u_a = −s(x) NW(c)), so a positive value pushes along the stated direction:

* finger: d_i = ‖(p − v_i) − e_i e_iᵀ(p − v_i)‖ (fingertip p to the edge line),
  c_i = ρ (1 + exp(d_i / σ_c²))⁻² exp(d_i / σ_c²) (as printed; the exact derivative's σ_c⁻² and
  sign are folded into ρ), an **opening** acceleration of the finger's flex (≥ 0);
* reach: d_i = (q − v_i) − e_i e_iᵀ(q − v_i) (edge line to the hand point q),
  c_i = ϱ d_i σ_d⁻² exp(−½ ‖d_i‖² σ_d⁻²), pushed away from the edges, expressed in the task
  frame; the approach axis x_p is left out unless asked (``along_approach``), so the final
  approach is kept.

Preshape (§3.3) in a finger's frame (origin at its flex joint; **chosen**: y_f along the finger
at flex 0, x_f the direction the fingertip moves as the flex grows from 0, z_f = x_f × y_f the
flex axis, so the finger moves in the x_f–y_f plane, which is the paper's "the plane reduces to a
line in the finger's X–Y plane"; the spec's "z orthogonal to the palm" does not fit a finger
that flexes about an axis parallel to the palm, and only the motion plane matters here):

  w_i = exp(−v_x²/σ_x² − v_y²/σ_y² − v_z²/σ_z²),  φ = ½ atan2(Σ w_i sin 2θ_i, Σ w_i cos 2θ_i),
  θ_i = atan2(e_iy, e_ix) (the spec's wrap-free form of the paper's mean of arctan(e_y/e_x)),
  written as the principal axis of the orientation tensor T = Σ_i w_i ℓ_i² û_i û_iᵀ + W_⊥ C / tr C
  (ℓ_i = ‖e_i,xy‖ the in-plane length of e_i, û_i = e_i,xy / ℓ_i, W_⊥ = Σ_i w_i (1 − ℓ_i²), C the
  w-weighted covariance of the in-plane positions): for edgels in the finger's plane (ℓ_i = 1)
  this is exactly the doubled-angle mean; **chosen** for edges that cross the plane (a box's top
  and bottom edges seen by a finger that wraps them): their in-plane direction is noise, so they
  give their weight to the line through their positions instead,
  p̃_y = Σ_i w_i (v_iy − tan φ v_ix) / Σ_i w_i (the paper's formula), i.e. the line
  y − tan φ x = p̃_y; written as n·p = c with n = (−sin φ, cos φ), c = n·v̄ (v̄ the weighted
  mean), which stays finite for vertical lines. The finger's flex θ puts the fingertip on that
  line (1-DoF IK of the planar chain of :class:`FingerGeometry`: the first crossing when the
  finger closes from θ = 0, by a grid scan and bisection); with Σ w_i below ``min_weight`` or no
  crossing in the flex range the demonstrated preshape is kept.

References: O. Kroemer, R. Detry, J. Piater, J. Peters, "Combining active learning and reactive
control for robot grasping", Robotics and Autonomous Systems 58 (2010) 1105–1116; D.-H. Park,
H. Hoffmann, P. Pastor, S. Schaal, "Movement reproduction and obstacle avoidance with dynamic
movement primitives and potential fields", Humanoids 2008 (the training amplitude, η = 0).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from jax.typing import ArrayLike

from mpjax._checks import check_float, check_int, check_interval, concrete
from mpjax._struct import config_dataclass, pytree_dataclass
from mpjax.primitives import dmp

# ---------------------------------------------------------------------------------------------
# Task frame and amplitude (§3.4)


def task_frame(start: jax.Array, goal: jax.Array, approach: jax.Array) -> jax.Array:
    """R (3, 3) with columns x_p = −a, y_p (from s towards g, ⟂ x_p), z_p = x_p × y_p.

    ``approach`` is normalised here. When g − s is along the approach (its perpendicular part
    below √eps of its length), y_p is the world axis least aligned with x_p, made orthogonal to
    it (any y_p then gives the same reach, whose Y and Z goals are 0).
    """
    x = -approach / jnp.linalg.norm(approach)
    d = goal - start
    perp = d - x * jnp.dot(x, d)
    perp = perp - x * jnp.dot(x, perp)  # twice (Gram–Schmidt): rounding leaves a part along x
    axis = jnp.eye(3, dtype=x.dtype)[jnp.argmin(jnp.abs(x))]
    fallback = axis - x * jnp.dot(x, axis)
    n = jnp.linalg.norm(perp)
    # below √eps of ‖g − s‖ the perpendicular part is rounding, not a direction
    small = n <= math.sqrt(float(jnp.finfo(x.dtype).eps)) * jnp.linalg.norm(d)
    y = jnp.where(small, fallback / jnp.linalg.norm(fallback), perp / jnp.where(small, 1.0, n))
    z = jnp.cross(x, y)
    return jnp.stack([x, y, z], axis=1)


def robust_amplitude(
    goal: ArrayLike, start: ArrayLike, train_goal: ArrayLike, train_start: ArrayLike, eta
) -> jax.Array:
    """a = |η (g − y0) + (1 − η)(g_T − y0_T)| per DMP dimension (§3.4b); shapes broadcast.

    η = 1 gives |g − y0|, η = 0 the training amplitude (Park et al. 2008). Being an absolute value,
    the amplitude never reverses the demonstrated approach (the forcing term keeps its sign).

    Raises:
      ValueError: a concrete η outside [0, 1].
    """
    if concrete(eta) is not None:
        check_interval("eta", eta, 0.0, 1.0, low_open=False)
    g, y0, gt, y0t = (jnp.asarray(v) for v in (goal, start, train_goal, train_start))
    return jnp.abs(eta * (g - y0) + (1.0 - eta) * (gt - y0t))


# ---------------------------------------------------------------------------------------------
# Phase-gated strength (§3.5)


@config_dataclass
class StrengthProfile:
    """A target strength profile over the movement's normalised time u = t/τ ∈ [0, 1]: ``peak``
    on [``rise_end``·(rise_start > 0), ``hold_end``], raised-cosine ramps of width ``ramp`` before
    (when ``rise_start`` > 0) and after, 0 elsewhere.

    The [P] defaults of spec §3.5: reach strongest in the first 70 % (:data:`REACH_PROFILE`),
    fingers on [0.7, 0.95] (:data:`FINGER_PROFILE`).
    """

    peak: float = 1.0
    rise_start: float = 0.0
    hold_end: float = 0.7
    ramp: float = 0.1

    def __post_init__(self) -> None:
        check_float("StrengthProfile.peak", self.peak, 0.0, low_open=False)
        check_interval("StrengthProfile.rise_start", self.rise_start, 0.0, 1.0, low_open=False)
        check_interval("StrengthProfile.hold_end", self.hold_end, 0.0, 1.0)
        check_interval("StrengthProfile.ramp", self.ramp, 0.0, 0.5)
        if self.rise_start + (self.ramp if self.rise_start > 0 else 0.0) > self.hold_end:
            raise ValueError(
                f"StrengthProfile: rise_start={self.rise_start} (+ ramp {self.ramp}) must not pass "
                f"hold_end={self.hold_end}"
            )

    def __call__(self, u: jax.Array) -> jax.Array:
        """The target at normalised times u (any shape)."""

        def cos_ramp(z):  # 0 → 1 over z ∈ [0, 1]
            return 0.5 - 0.5 * jnp.cos(math.pi * jnp.clip(z, 0.0, 1.0))

        up = jnp.where(self.rise_start > 0, cos_ramp((u - self.rise_start) / self.ramp), 1.0)
        down = 1.0 - cos_ramp((u - self.hold_end) / self.ramp)
        return self.peak * up * down


REACH_PROFILE = StrengthProfile(peak=1.0, rise_start=0.0, hold_end=0.7, ramp=0.15)
# the spec's [0.7, 0.95] with the fall over [0.9, 1.0]: 25 basis functions spaced 0.04 apart in time
# cannot follow a 0.05-wide fall (largest fit error 0.18 there; 0.05 with this profile)
FINGER_PROFILE = StrengthProfile(peak=1.0, rise_start=0.6, hold_end=0.9, ramp=0.1)


def fit_strength(config: dmp.Config, profile: StrengthProfile, n_points: int = 200, ridge: float = 1e-8) -> jax.Array:
    """Weights w (K,) of s(x) = Σψ_i w_i x / Σψ_i fit (ridge least squares on ``n_points`` times
    u_n = n / (n_points − 1)) to ``profile``; x(u) = exp(−α_x u) with τ = 1 (the profile is over
    normalised time, so the weights serve any τ). Late in the movement x is small, so the finger
    profile's weights are large (spec §3.5 [P])."""
    check_int("n_points", n_points, 2)
    check_float("ridge", ridge, 0.0, low_open=False)
    u = jnp.linspace(0.0, 1.0, n_points)
    phi = dmp.normalized_basis(config, dmp.phase(config, 1.0, u))  # (n, K)
    target = profile(u)
    scale = jnp.mean(phi**2)
    a = phi.T @ phi + ridge * scale * n_points * jnp.eye(phi.shape[1], dtype=phi.dtype)
    return jnp.linalg.solve(a, phi.T @ target)


def strength(config: dmp.Config, weights: jax.Array, x: jax.Array) -> jax.Array:
    """s(x) ≥ 0 (any shape of x): the forcing-term form, so it vanishes with x (the goal stays
    free); clipped at 0, since the fit's small ripples below 0 would turn detractors into
    attractors."""
    return jnp.maximum(dmp.normalized_basis(config, jnp.asarray(x)) @ weights, 0.0)


# ---------------------------------------------------------------------------------------------
# Detractor fields (§3.5)


@pytree_dataclass
class DetractorParams:
    """Constants of the detractor fields (spec §4 [P] defaults; traced, so they can be swept).

    Attributes:
      relevance: h (3,), 1/m², the relevance length scales (default 1/0.03² each).
      finger_scale: ρ, rad/s², the finger detractor's scale.
      finger_length: σ_c² read as a length, m (the sigmoid's argument is d / σ_c²; default 0.01).
      reach_scale: ϱ, m²/s², the reach detractor's scale (its force is ϱ d σ_d⁻² e^{…}: at the
        peak, d = σ_d, an acceleration of ϱ e^{−½}/σ_d).
      reach_length: σ_d, m (default 0.03).
      scene_finger_scale, scene_finger_length: ρ and σ_c² (a length) of the finger field of the
        *scene's* edges (clutter, support), which closes the fingers near them (the paper's
        optional "similar potential", §3.5; **chosen** defaults 40 rad/s² and 0.03 m: a hand
        passing clutter at 20 cm/s has ~0.1 s to fold its fingers, so the field reaches further
        than the object's).
    """

    relevance: jax.Array
    finger_scale: jax.Array
    finger_length: jax.Array
    reach_scale: jax.Array
    reach_length: jax.Array
    scene_finger_scale: jax.Array
    scene_finger_length: jax.Array


def default_detractor_params(
    relevance: float = 1.0 / 0.03**2,
    finger_scale: float = 2.0,
    finger_length: float = 0.01,
    reach_scale: float = 0.05,
    reach_length: float = 0.03,
    scene_finger_scale: float = 40.0,
    scene_finger_length: float = 0.03,
    dtype=None,
) -> DetractorParams:
    """:class:`DetractorParams` from scalars (the spec's [P] values; ϱ = 0.05 m²/s² is ours).

    Raises:
      ValueError: a non-positive or non-finite constant (ρ, ϱ may be 0).
    """
    check_float("relevance", relevance, 0.0)
    check_float("finger_scale", finger_scale, 0.0, low_open=False)
    check_float("finger_length", finger_length, 0.0)
    check_float("reach_scale", reach_scale, 0.0, low_open=False)
    check_float("reach_length", reach_length, 0.0)
    check_float("scene_finger_scale", scene_finger_scale, 0.0, low_open=False)
    check_float("scene_finger_length", scene_finger_length, 0.0)
    dtype = jnp.result_type(float) if dtype is None else dtype
    return DetractorParams(
        relevance=jnp.full((3,), relevance, dtype),
        finger_scale=jnp.asarray(finger_scale, dtype),
        finger_length=jnp.asarray(finger_length, dtype),
        reach_scale=jnp.asarray(reach_scale, dtype),
        reach_length=jnp.asarray(reach_length, dtype),
        scene_finger_scale=jnp.asarray(scene_finger_scale, dtype),
        scene_finger_length=jnp.asarray(scene_finger_length, dtype),
    )


def _perpendicular(p: jax.Array, v: jax.Array, e: jax.Array) -> jax.Array:
    """(E, 3): the vector from each edge line (through v_i along unit e_i) to p, ⟂ e_i."""
    d = p[None, :] - v
    return d - e * jnp.sum(d * e, axis=1, keepdims=True)


def _blend(p: jax.Array, v: jax.Array, valid: jax.Array, relevance: jax.Array, c: jax.Array) -> jax.Array:
    """NW(c) = Σ r_i c_i / Σ r_j over the valid edgels (c (E,) or (E, k)); 0 if none is relevant."""
    q = jnp.sum((v - p[None, :]) ** 2 * relevance[None, :], axis=1)
    q = jnp.where(valid, q, jnp.inf)
    r = jnp.exp(-(q - jnp.min(q)))  # shifted: the ratio is the same, and it does not underflow
    r = jnp.where(valid & jnp.isfinite(q), r, 0.0)
    total = jnp.sum(r)
    rc = r[:, None] * c if c.ndim == 2 else r * c
    out = jnp.sum(rc, axis=0) / jnp.where(total > 0, total, 1.0)
    return jnp.where(total > 0, out, jnp.zeros_like(out))


def finger_detractor(p: jax.Array, v: jax.Array, e: jax.Array, valid: jax.Array, params: DetractorParams) -> jax.Array:
    """() the opening acceleration NW(c_f) of a finger whose tip is at p (3,) (module docstring;
    multiply by s(x) for the phase gating). ≥ 0; it falls off as the tip leaves the edges."""
    d = jnp.linalg.norm(_perpendicular(p, v, e), axis=1)
    z = jnp.minimum(d / params.finger_length, 80.0)  # exp(80) is finite in float32; the force is ~e^{−z} there
    c = params.finger_scale * jnp.exp(z) / (1.0 + jnp.exp(z)) ** 2
    return _blend(p, v, valid, params.relevance, c)


def reach_detractor(
    q: jax.Array, v: jax.Array, e: jax.Array, valid: jax.Array, params: DetractorParams, frame: jax.Array,
    along_approach: bool = False,
) -> jax.Array:  # fmt: skip
    """(3,) the task-frame acceleration NW(c_h) of the hand point q (3,) away from the edges
    (module docstring; ``frame`` R (3, 3) from :func:`task_frame`; the x_p component is 0 unless
    ``along_approach``). Multiply by s(x) for the phase gating."""
    d = _perpendicular(q, v, e)
    sd2 = params.reach_length**2
    c = params.reach_scale * d / sd2 * jnp.exp(-0.5 * jnp.sum(d * d, axis=1, keepdims=True) / sd2)  # (E, 3) world
    acc = frame.T @ _blend(q, v, valid, params.relevance, c)
    return acc if along_approach else acc.at[0].set(0.0)


# ---------------------------------------------------------------------------------------------
# Preshape from the local contact line (§3.3)


@config_dataclass
class FingerGeometry:
    """A finger's planar chain in its frame (module docstring): the proximal link of length
    ``proximal`` turns by the flex θ from y_f towards x_f; the distal link of length ``distal``
    is bent by ``bend`` more and follows at ``coupling``·θ (Barrett: ≈ 1/3); flex range
    [0, ``max_flex``]. Lengths to the fingertip's contact point (m)."""

    proximal: float = 0.07
    distal: float = 0.056
    bend: float = 0.0
    coupling: float = 1.0 / 3.0
    max_flex: float = 2.4

    def __post_init__(self) -> None:
        check_float("FingerGeometry.proximal", self.proximal, 0.0)
        check_float("FingerGeometry.distal", self.distal, 0.0, low_open=False)
        check_float("FingerGeometry.bend", self.bend, -math.pi, math.pi)
        check_float("FingerGeometry.coupling", self.coupling, 0.0, 2.0, low_open=False)
        check_float("FingerGeometry.max_flex", self.max_flex, 0.0, 2 * math.pi)

    def tip(self, flex: jax.Array) -> jax.Array:
        """(…, 2) the fingertip (x_f, y_f) at flex θ (any shape)."""
        a1 = flex
        a2 = flex * (1.0 + self.coupling) + self.bend
        x = self.proximal * jnp.sin(a1) + self.distal * jnp.sin(a2)
        y = self.proximal * jnp.cos(a1) + self.distal * jnp.cos(a2)
        return jnp.stack([x, y], axis=-1)


@config_dataclass
class PreshapeConfig:
    """Constants of the contact line: ``sigma`` (σ_x, σ_y, σ_z) m, the edgels' weight lengths in
    the finger frame (**chosen**: 8 cm in the finger's plane, about the reach of a 12.6 cm finger
    that bends, and 1.2 cm across it, the finger's half-width plus noise; the spec's [P] 4/4/1.5 cm
    weighs out the lower edges of a box a finger wraps); ``min_weight``: Σ w_i below it keeps the
    demonstrated preshape, as does a line ``coherence`` below ``min_coherence``; ``grid`` flex
    samples of the crossing scan and ``bisections`` refinement steps."""

    sigma: tuple[float, float, float] = (0.08, 0.08, 0.012)
    min_weight: float = 1e-3
    min_coherence: float = 0.5
    grid: int = 64
    bisections: int = 30

    def __post_init__(self) -> None:
        if len(self.sigma) != 3:
            raise ValueError(f"PreshapeConfig.sigma={self.sigma!r} must be three lengths (σ_x, σ_y, σ_z)")
        for k, s in enumerate(self.sigma):
            check_float(f"PreshapeConfig.sigma[{k}]", s, 0.0)
        check_float("PreshapeConfig.min_weight", self.min_weight, 0.0)
        check_interval("PreshapeConfig.min_coherence", self.min_coherence, 0.0, 1.0, low_open=False)
        check_int("PreshapeConfig.grid", self.grid, 2)
        check_int("PreshapeConfig.bisections", self.bisections, 0)


def contact_line(config: PreshapeConfig, v: jax.Array, e: jax.Array, valid: jax.Array) -> tuple[jax.Array, ...]:
    """The local contact line from the edgels (E, 3) in the finger frame.

    Returns:
      (φ (), p̃_y (), n (2,), c (), total weight (), coherence ()): the line y − tan φ x = p̃_y
      (the paper's p̃_y; inf where the line is vertical) as n·(x, y) = c (finite always), and how
      well one direction dominates the orientation tensor ((λ₁ − λ₂)/(λ₁ + λ₂) ∈ [0, 1]).
    """
    sig = jnp.asarray(config.sigma, v.dtype)
    w = jnp.where(valid, jnp.exp(-jnp.sum((v / sig[None, :]) ** 2, axis=1)), 0.0)
    total = jnp.sum(w)
    safe = jnp.where(total > 0, total, 1.0)
    # the orientation tensor (module docstring): ℓ² û ûᵀ = e_xy e_xyᵀ, so T_xx − T_yy and 2 T_xy
    # of the direction part are Σ w (e_x² − e_y²) and Σ w 2 e_x e_y (ℓ² cos 2θ, ℓ² sin 2θ)
    mean = jnp.sum(w[:, None] * v[:, :2], axis=0) / safe
    d = v[:, :2] - mean[None, :]
    cov = (w[:, None, None] * d[:, :, None] * d[:, None, :]).sum(axis=0) / safe
    trace = jnp.trace(cov)
    across = jnp.sum(w * (1.0 - jnp.minimum(e[:, 0] ** 2 + e[:, 1] ** 2, 1.0)))
    spread = jnp.where(trace > 0, across / jnp.where(trace > 0, trace, 1.0), 0.0) * cov
    cos2 = jnp.sum(w * (e[:, 0] ** 2 - e[:, 1] ** 2)) + spread[0, 0] - spread[1, 1]
    sin2 = jnp.sum(w * 2.0 * e[:, 0] * e[:, 1]) + 2.0 * spread[0, 1]
    phi = 0.5 * jnp.arctan2(sin2, cos2)
    p_y = jnp.sum(w * (v[:, 1] - jnp.tan(phi) * v[:, 0])) / safe
    n = jnp.stack([-jnp.sin(phi), jnp.cos(phi)])
    # coherence = (λ₁ − λ₂)/(λ₁ + λ₂) of T: 1 for edgels along one line, ≈ 0 where no direction dominates
    weight = jnp.sum(w * jnp.minimum(e[:, 0] ** 2 + e[:, 1] ** 2, 1.0)) + jnp.where(trace > 0, across, 0.0)
    coherence = jnp.hypot(cos2, sin2) / jnp.where(weight > 0, weight, 1.0)
    return phi, p_y, n, jnp.dot(n, mean), total, coherence


def preshape_flex(
    config: PreshapeConfig, finger: FingerGeometry, v: jax.Array, e: jax.Array, valid: jax.Array, demo_flex: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """The flex that puts the fingertip on the contact line, or ``demo_flex``.

    Args:
      v, e, valid: edgels in the finger frame (E, 3), (E, 3), (E,).
      demo_flex: () the demonstrated preshape (the fallback).

    Returns:
      (flex (), used_line () bool): the first crossing of the line when the finger closes from 0,
      or ``demo_flex`` where Σ w_i < ``min_weight``, the line's coherence < ``min_coherence`` (no
      direction dominates: a single visible edge crossing the finger's plane, say) or no crossing
      lies in [0, max_flex].
    """
    _, _, n, c, total, coherence = contact_line(config, v, e, valid)
    grid = jnp.linspace(0.0, finger.max_flex, config.grid, dtype=v.dtype)
    side = finger.tip(grid) @ n - c  # (G,)
    crosses = jnp.sign(side[1:]) != jnp.sign(side[:-1])
    k = jnp.argmax(crosses)
    found = jnp.any(crosses) & (total >= config.min_weight) & (coherence >= config.min_coherence)

    def bisect(_, lohi):
        lo, hi = lohi
        mid = 0.5 * (lo + hi)
        same = jnp.sign(finger.tip(mid) @ n - c) == jnp.sign(finger.tip(lo) @ n - c)
        return jnp.where(same, mid, lo), jnp.where(same, hi, mid)

    lo, hi = jax.lax.fori_loop(0, config.bisections, bisect, (grid[k], grid[k + 1]))
    return jnp.where(found, 0.5 * (lo + hi), demo_flex), found


def to_frame(origin: jax.Array, rotation: jax.Array, points: jax.Array) -> jax.Array:
    """World points (…, 3) into the frame with world ``origin`` (3,) and axes ``rotation`` (3, 3)
    (columns): Rᵀ(p − o)."""
    return (points - jnp.reshape(origin, (1,) * (jnp.ndim(points) - 1) + (3,))) @ rotation


def directions_to_frame(rotation: jax.Array, directions: jax.Array) -> jax.Array:
    """World directions (…, 3) into the frame with axes ``rotation`` (3, 3) (columns)."""
    return directions @ rotation


__all__ = [
    "FINGER_PROFILE",
    "REACH_PROFILE",
    "DetractorParams",
    "FingerGeometry",
    "PreshapeConfig",
    "StrengthProfile",
    "contact_line",
    "default_detractor_params",
    "directions_to_frame",
    "finger_detractor",
    "fit_strength",
    "preshape_flex",
    "reach_detractor",
    "robust_amplitude",
    "strength",
    "task_frame",
    "to_frame",
]
