"""Continuum Gaussian Bandits (CGB): a GP-UCB bandit over a box, maximised by bounded monotone ascent.

Kroemer, Detry, Piater, Peters (2010), §2 and Algorithm 1 (spec grasping_cgb_reactive §2). The
learner models the reward of an action x ∈ [low, high] ⊂ ℝ^d with a Gaussian process, scores
actions by the merit M(x) = μ(x) + c σ(x) (UCB, c = 1 in the paper) and executes the best local
maximum of M reached by a monotone ascent started from **every** action tried so far.

Notation (N ≤ N_max data in a fixed-capacity buffer, d the action dimension):

  y_1 … y_N     the actions tried so far (``state.gp.x``), t their rewards (``state.gp.y``)
  k(x, y)       σ_a² exp(−½ (x − y)ᵀ W (x − y)),  W = diag(1/ℓ²),  σ_a = 0.75   (paper §2.2)
  C             K + σ_s² I,  α = C⁻¹ t,  Γ = C⁻¹ = (γ_ij)                        (Alg. 1 "α and γ")
  μ(x)          Σ_j α_j k(x, y_j)                                               (paper §2.2)
  v(x) = σ²(x)  σ_a² − Σ_ij γ_ij k(x, y_i) k(x, y_j)                           (paper §2.2)
  M(x)          μ(x) + c √v(x)                                                  (paper §2.3)
  ξ = x / ℓ     whitened coordinates (the kernel is isotropic with unit widths in ξ);
                η_j = y_j / ℓ,  D_j(ξ) = ‖ξ − η_j‖²,  η̄_ij = (η_i + η_j)/2,  Δ²_ij = ‖η_i − η_j‖²
  g             ∇_ξ M(x_n), the gradient in whitened coordinates
  m             the maximum step (``Config.max_step``, in ξ units: m = 1 is one length scale)
  B_r           the ball ‖ξ − ξ_n‖ ≤ r in which the bounds hold

Both μ and v are weighted sums of Gaussians (paper §2.2, §2.4; spec §2.2):

  μ(x) = Σ_j a_j exp(−½ D_j),            a_j = σ_a² α_j
  v(x) = σ_a² + Σ_ij c_ij exp(−‖ξ − η̄_ij‖²),   c_ij = −γ_ij σ_a⁴ exp(−¼ Δ²_ij)
  (because ½D_i + ½D_j = ‖ξ − η̄_ij‖² + ¼Δ²_ij, which also gives the pair distances in O(N²)
  from the N distances D_j, without forming the midpoints)

Update step (paper Eq. 2 and §2.5, reconstructed in spec §2.4–2.5):

  s = u⁻¹ g, truncated to ‖s‖ ≤ m;  x_{n+1} = clip(x_n + ℓ ⊙ s, low, high)        (paper Eq. 2)
  u = q(μ) + c [ q(v) / (2 √p(v)) + G(v)² / (4 p(v)^{3/2}) ]                      (spec §2.4 [P])

with q(·) an upper bound on the spectral norm of the Hessian over B_r, p(v) a lower bound on v
and G(v) an upper bound on ‖∇v‖ over B_r. The last term is the curvature of √v that the
paper's q(v)/(2√p(v)) leaves out (∇²√v = ∇²v/(2√v) − ∇v∇vᵀ/(4v^{3/2})); with it, u bounds
‖∇²M‖ on B_r and the lower bound of the paper's §2.5,

  M(x_{n+1}) − M(x_n) ≥ gᵀΔ − ½ u ‖Δ‖² ≥ ½ u ‖Δ‖²  (Δ = ξ_{n+1} − ξ_n)               (paper §2.5)

holds also after the box projection (a projected gradient step of length ≤ 1/u on a function
whose curvature is bounded by u on the segment: gᵀΔ ≥ u‖Δ‖²), so the merit never decreases.

Local bounds by superposition (paper §2.4: "the upper bound … is given by the sum of the local
upper bounds of each Gaussian"). One term c·exp(−(λ/2)‖δ‖²), δ = ξ − z, has the Hessian
c(λ²δδᵀ − λI)e^{−λ‖δ‖²/2} of spectral norm |c| λ h(λ‖δ‖²), h(w) = max(1, |w − 1|) e^{−w/2}.
h decreases on [0, 2], increases on [2, 3] and decreases after 3, so its exact supremum over
the ball (‖δ‖ ∈ [ρ⁻, ρ⁺], ρ^∓ = max(0, ‖ξ_n − z‖ ∓ r)) is

  ĥ = max( h(λ ρ⁻²), h(clip(3, λ ρ⁻², λ ρ⁺²)) )

(tighter than the spec's 1.89 λ e^{−ρ²/4}, and equal to it in spirit). Hence

  q(μ) = Σ_j |a_j| ĥ_j(λ = 1),    q(v) = Σ_ij |c_ij| 2 ĥ_ij(λ = 2)
  G(v) = ‖∇v(x_n)‖ + q(v) r                       (∇v is q(v)-Lipschitz on the ball)
  p(v) = max( v(x_n) − ‖∇v(x_n)‖ r − ½ q(v) r²,    (Taylor, with the same curvature bound)
              σ_a² σ_s² / (σ_s² + σ_a² Σ_j e^{−ρ⁻_j²}),   (information bound, below)
              ε )

The information bound: writing f(y_j) = β_j f(x) + e_j with β_j = k(x, y_j)/σ_a² and e
independent of f(x), the noise of the observations about f(x) has covariance ⪰ σ_s² I, so the
posterior precision is at most 1/σ_a² + ‖β‖²/σ_s², i.e. v(x) ≥ σ_a²σ_s²/(σ_s² + σ_a²‖β‖²),
‖β‖² = Σ_j e^{−D_j} (the GP's jitter counts as noise). It is what keeps p(v) > 0 next to the
data, where the superposition lower bound of the spec (σ_a² plus signed terms) is useless
because the γ_ij of close points are large and of both signs.

Posterior bound (``Config.bound="posterior"``, the default; **Chosen**). The paper's §2.5
argument needs only a lower bound on the directional second derivative along the step,
eᵀ∇²M e ≥ −u, not a bound on |∂²M|. The GP itself gives one that does not suffer from the
cancellations of the superposition (whitened units, unit vector e, f the latent GP, Cov/Var
posterior):

  eᵀ∇²σ e = Cov(∂²_e f, f)/σ + Var(∂_e f | f(x))/σ ≥ −√Var(∂²_e f) ≥ −√(3 σ_a²)
  |eᵀ∇²μ e| = |⟨μ, ∂²_e k(x, ·)⟩_H| ≤ ‖μ‖_H √(3 σ_a²),   ‖μ‖²_H = αᵀKα

(Cauchy–Schwarz; posterior variances are at most the prior's, Var(∂²_e f) ≤ 3σ_a² for the
unit-width Gaussian kernel; the second line is the RKHS reproducing property). Hence
u = min(q(μ), √(3σ_a²)‖μ‖_H) + c √(3σ_a²), valid everywhere. Measured on the 1-D benchmark-like
problem (50 samples, ℓ = 0.08, σ_s² = 8.3·10⁻⁴, float32): the superposition q(v) is ~7·10³
against a true ‖∇²v‖ of O(1) (the γ_ij of close samples are ~1/σ_s² with both signs), p(v) ~10⁻⁴,
so u ~ 10¹⁰ and the paper's step is ~10⁻¹¹: the ascent never leaves its start. With
σ_s² = 0.05 on 5 samples it needs > 2000 steps to converge, the posterior bound ~20.
``"superposition"`` stays available as the paper's literal rule (and is tested).

Expanded step (``Config.step="expand"``, the default for d = 1; **Chosen**, a speed deviation
from the paper's literal Eq. 2, which stays available as ``step="bound"``). The bound u is 5–10× the true
curvature (measured on the benchmark problems), so the guaranteed step alone needs 80–200 steps
per ascent. Each step therefore also evaluates the merit at the expanded steps along the same
direction, c·Δ for the static factors c ∈ ``expansions`` (default 8, 64), each truncated to
‖c·Δ‖ ≤ m and clipped to the box in the same way:

  x_c = clip(x_n + ℓ ⊙ min(c‖Δ‖, m) ĝ, low, high),  c ∈ {1} ∪ expansions,  ĝ = g/‖g‖
  x_{n+1} = argmax_c M(x_c)                      (non-finite merits rank worst; ties: smaller c)

The guaranteed step (c = 1) is one of the candidates, so M(x_{n+1}) ≥ M(x_1) ≥ M(x_n) + ½u‖Δ‖²:
the bound's guarantee still holds and the merit never decreases (the issue's "backtrack so the
merit never decreases"). It is a coarse line search on a geometric grid. The merits of the C
candidates need k and L⁻¹k only (one (C, N) × (N, N) product, batched over the starts by vmap);
the gradient of the chosen one reuses its k and L⁻¹k (one more N × N product), so a step costs
about (C + 1)/2 steps of the literal rule. Measured on the benchmark problems (float32,
``benchmarks.cgb``, mean/max accepted steps per ascent, literal → expanded): d = 1, N = 50:
134/200 → 10/19; d = 1, N = 200: 143/200 → 6/13; d = 6, N = 100: 190/200 → 23/37; d = 6, N = 200:
196/200 → 33/118. The factor grid was chosen by (C + 1) × max steps (the vmapped loop runs as
long as its slowest start) among {2, 4, 8, 16}, {4, 16, 64, 256}, {3, 9, 27, 81}, {8, 64},
{16, 256}, {4, 32, 256}, {6, 36, 216}, {8, 64, 512}; large factors matter on near-flat saddles,
where the guaranteed step is far below the curvature limit for tens of steps. That slowest start
stays sensitive to the grid (99–198 steps across these grids): it creeps along a ridge (the
Hessian of M there has eigenvalues −0.62 … −0.10 and one ≈ 0, the gradient along the flat
direction ~5·10⁻⁴), where any gradient step, whatever its length, zigzags across the ridge.
A per-start adaptive factor (trust-region style: ×4 when the largest factor wins, ÷4 when Δ
wins) did not help (d = 6, N = 200: 140 steps; N = 100: 39), nor did conjugate-gradient or
momentum candidates on the same grid (77–111) or BFGS (84): the ridge needs curvature.

Newton step (``Config.step="newton"``, the default for d ≥ 2 through ``step="auto"``;
**Chosen**). The step also evaluates shifted Newton steps on the exact Hessian H = ∇²_ξ M
(whitened units), restricted to the free coordinates F (those not pressed against a box face
by the gradient: projected Newton; the others are held fixed):

  s_k = (λ_k I − H_F)⁻¹ g_F,  λ_k = max(0, λ_max(H_F)) + ν_k u,  ν_k ∈ ``shifts`` (10⁻⁴, 10⁻²)
  candidates: Δ, c·Δ (c ∈ ``newton_expansions`` = (8,)), x_n + ℓ ⊙ s_k (‖s_k‖ ≤ m, box-clipped)

(a Levenberg–Marquardt / trust-region path through one d × d eigendecomposition: near a
maximum λ_max < 0 and ν → 0 is Newton's step, quadratic convergence; on a ridge or saddle the
step along the flat or convex directions is long, truncated to m). The guaranteed step Δ is
still a candidate and the best finite merit is taken, so the gain ≥ ½u‖Δ‖² and monotonicity
hold as for ``"expand"``. The Hessian reuses k, w and β = C⁻¹k of the gradient:

  ∇²μ = Σ_j α_j k_j (δ_jδ_jᵀ − I),  ∇²v = −2 (JᵀJ + Σ_j β_j k_j (δ_jδ_jᵀ − I)),  J = L⁻¹∇_ξ k
  ∇²σ = ∇²v/(2σ) − ∇v∇vᵀ/(4σ³),  ∇²M = ∇²μ + c ∇²σ,  δ_j = ξ − η_j

(Σ_j a_j δ_jδ_jᵀ is formed as Σa ξξᵀ − ξbᵀ − bξᵀ + Σ_j a_j η_jη_jᵀ, b = Σ_j a_j η_j, with the
η_jη_jᵀ precomputed in :class:`Model`: one GEMM over the starts instead of tiny per-start
products). J costs d matrix–vector products with L⁻¹, so a step costs about C + 1 + d of them
(d = 6: 10 against 4 of ``"expand"``; ~2× the time per step on a CPU). Measured (float32,
``benchmarks.cgb``, mean/max accepted steps, ``"expand"`` → ``"newton"``): d = 6, N = 10:
19/36 → 7/9; N = 50: 20/46 → 7/11; N = 100: 23/37 → 9/15; N = 200: 33/118 → 9/17; the best
merit is the same to 10⁻⁷ in every case and the NumPy float64 peer takes the same steps
(9.3 mean at N = 200). Time per decision on a loaded 2-core CPU (interleaved, min of 15):
d = 6, N = 200: 379 → 148 ms; N = 100: 27 → 30 ms (fewer steps, each dearer: even); on a GPU,
where the loop is latency-bound, the iterations drop from 40 to 16 (not measured here). Among
the candidate sets tried (ν ∈ {10⁻³}, {10⁻²}, {10⁻⁴}, {10⁻⁶, 10⁻³}, {10⁻⁴, 10⁻², 1}, with
and without 8Δ, 64Δ) this one had the fewest max steps; a single shift or no c·Δ leaves some
starts at 30–190 steps. Without the JᵀJ term (a cheaper, inexact Hessian) the steps grow back
to 56/86. For d = 1 it gives no gain: the slow 1-D starts cross several length scales at the
maximum step m (8–10 steps of length m), which no step rule shortens, so ``"auto"`` keeps
``"expand"`` there (d = 1, N = 200: 6.4/13 steps either way).

Near-duplicate starts (checked, not done): merging starts closer than ``distinct_radius``
into one ascent would save nothing here. The ascents are vmapped over all N_max slots with
fixed shapes, so a merged (frozen) lane still costs its share of every step, and the loop
length is that of the slowest start, which a duplicate of a faster one does not set. Only
exact duplicates give identical ascents; near ones end at maxima that differ slightly, and
the paper ascends from every action.

Fewer stopping tests (``Config.check_every``, default 4; **Chosen**). The ``lax.while_loop`` body
takes ``check_every`` steps (an unrolled ``fori_loop``) before its stopping test, since every
test of the condition is a device→host synchronisation on a GPU. A start that has stopped is
frozen by masking (its x, merit, step count and status do not change), so the result is the
same for every ``check_every``; at most ``check_every − 1`` wasted steps are computed at the end.

Stopping (spec §2.4 [P]): a start stops when its whitened step ‖ξ_{n+1} − ξ_n‖ < ``tolerance``, when a step
would not increase the computed merit (a float32 safeguard: the bound guarantees the increase
in exact arithmetic only), or after ``max_ascent_steps`` steps.

Selection and diagnostics (paper §2.3, Alg. 1, §4.1.2): the action is the candidate maximum of
largest merit; ``info["exploitation"]`` = μ(x*)/M(x*); ``info["converged"]`` is the paper's
convergence criterion μ(x*) > max{M(x_j*) : x_j* another candidate maximum}.

Pose mode (spec §2.1, §8.1 [P]): a grasp is (p, ω) ∈ ℝ⁶ with p the position and ω = log(R_refᵀR)
the rotation vector of the hand orientation R around a reference R_ref (the chart of
:mod:`mpjax.grasping.pose`); the kernel is Euclidean in ℝ⁶ with separate widths.

Choices where the texts are silent (**Chosen**):

* **Default bound** ``"posterior"`` (above) instead of the paper's superposition.
* **Default step** ``"auto"``: ``"newton"`` for d ≥ 2, ``"expand"`` for d = 1, and ``check_every``
  = 4 (above); ``step="expand"`` keeps the static factors for any d, ``step="bound"`` is Eq. 2
  literally.
* **Whitened, scalar step.** The ascent and its bounds live in ξ = x/ℓ, where the kernel is
  isotropic: s = g/u with one scalar u (the spec's "safer" scalar form of §2.5), which in x is
  the preconditioned step ℓ² ⊙ ∇_x M / u. ``max_step`` m and ``tolerance`` are in ξ units.
* **Radius ladder.** The bound region is not only the ball of radius m: u is evaluated for the
  static radii r_k = m·ratio^k (k < ``radius_levels``) and the longest valid step
  min(‖g‖/u_k, r_k) is taken (each is a valid step of the paper's rule with a smaller maximum
  step). Near a datum p(v) is small and a smaller region gives a much tighter Taylor bound.
* **p(v)** is the maximum of the Taylor and the information bounds (above), floored at
  ε = 10⁻¹² σ_a²; the spec's signed superposition lower bound is not used.
* **G(v)** by the Taylor argument rather than by superposition of gradient bounds.
* **Float32 safeguard.** A step is accepted only if the computed merit does not decrease (and is
  finite); otherwise the start stops where it is (counted in ``info["rejected"]``).
* **Candidates** are the end points of all N_max starts; unused slots and non-finite merits rank
  worst (−∞). ``n_maxima`` counts distinct candidates: greedy, by merit, candidates within
  ``distinct_radius`` (ξ units) of a better one are the same maximum. The convergence criterion
  compares with the candidates farther than ``distinct_radius`` from x*; with none, it holds.
* **Non-finite rewards** given to :func:`tell` or :func:`init` are replaced by
  ``Params.nonfinite_reward`` (default 0, the paper's failure reward) and counted in
  ``State.nonfinite``.
* **Defaults**: σ_a² = 0.75² (paper), σ_s² = 0.1²/12 (the spec's noise-matched benchmark value),
  ℓ = 0.1 (high − low), prior mean 0 (paper), c = 1 (paper), m = 1, tolerance 10⁻⁴,
  200 ascent steps (spec §4 [P]), ladder ratio 1/4 with 3 levels, expansions 8 and 64
  (``"expand"``), shifts 10⁻⁴ and 10⁻² with the expansion 8 (``"newton"``).
* The GP hyperparameters are those of ``params.gp`` at :func:`init` (they live in
  ``state.gp.params`` afterwards; ``state.replace(gp=gp.refit(config.gp, state.gp, new))``
  changes them, e.g. after :func:`mpjax.regression.gp.fit` on demonstrations, spec §8.1.3).
* ``ask`` takes a key for the ask/tell convention; CGB is deterministic and does not use it.

References: O. Kroemer, R. Detry, J. Piater, J. Peters, "Combining active learning and reactive
control for robot grasping", Robotics and Autonomous Systems 58 (2010) 1105–1116, §2 and
Algorithm 1 (spec grasping_cgb_reactive §2, §4, §8.1); C. Rasmussen, C. Williams, *Gaussian
Processes for Machine Learning* (2006) §2.2; P. Auer, N. Cesa-Bianchi, P. Fischer, "Finite-time
analysis of the multiarmed bandit problem" (2002) (UCB).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.linalg import solve_triangular
from jax.typing import ArrayLike, DTypeLike

from mpjax._checks import check_choice, check_float, check_int, concrete
from mpjax._struct import config_dataclass, pytree_dataclass, static_field
from mpjax.regression import gp as gp_lib
from mpjax.types import Key

__all__ = [
    "Config",
    "Maxima",
    "Model",
    "Params",
    "State",
    "ascend",
    "ascent_step",
    "ask",
    "bounds",
    "converged",
    "default_params",
    "init",
    "maxima",
    "merit",
    "model",
    "tell",
]

NAME = "cgb"
SIGMA_A = gp_lib.SIGMA_A  # paper §2.6: σ_a = 0.75
NOISE_VAR = gp_lib.NOISE_VAR  # spec §2.2 [P]: 0.1²/12
STATUS_TOLERANCE, STATUS_REJECTED, STATUS_MAX_STEPS = 0, 1, 2
_HIGHEST = jax.lax.Precision.HIGHEST
_P_FLOOR = 1e-12  # ε of p(v), relative to σ_a²
_GP_FIELDS = ("signal_var", "lengthscale", "noise_var", "mean")
BOUNDS = ("posterior", "superposition")
STEPS = ("auto", "newton", "expand", "bound")


# ---------------------------------------------------------------------------------------
# Containers


@config_dataclass
class Config:
    """Static sizes and ascent settings of CGB.

    Attributes:
      n_dims: d, the action dimension (6 for grasp poses, 1 for the benchmark).
      capacity: N_max, the most samples the fixed-size GP buffer holds; ``ask`` starts an
        ascent from every slot (unused ones are masked), so its cost grows with N_max.
      max_step: m > 0, the maximum step ‖ξ_{n+1} − ξ_n‖ in whitened units (1 = one length scale).
      max_ascent_steps: the most steps of one ascent (≥ 1).
      tolerance: an ascent stops once its whitened step is shorter than this (≥ 0).
      radius_levels: number of bound radii r_k = max_step · radius_ratio^k tried per step (≥ 1).
      radius_ratio: ratio of the radius ladder, in (0, 1).
      distinct_radius: candidates closer than this (whitened) are one maximum (> 0).
      bound: the curvature bound u of the step: ``"posterior"`` (default; one-sided, from the
        GP's posterior covariance, module docstring) or ``"superposition"`` (the paper's §2.4
        per-Gaussian bound on |∂²M|, with the √v curvature term).
      gp_update: how ``tell`` adds a point to the GP, ``"rank_one"`` or ``"refactor"``.
      step: the step rule: ``"auto"`` (default: ``"newton"`` for d ≥ 2, ``"expand"`` for d = 1;
        :attr:`rule`), ``"newton"`` (the guaranteed step Δ = g/u, the expanded steps c·Δ,
        c ∈ ``newton_expansions``, and shifted Newton steps on the exact Hessian of M, evaluated
        together, the best that does not decrease the merit taken; module docstring),
        ``"expand"`` (Δ and the expanded steps c·Δ, c ∈ ``expansions``) or ``"bound"`` (the
        paper's literal Eq. 2, Δ only).
      expansions: the static factors c > 1 of ``"expand"`` (default 8, 64).
      shifts: the shifts ν > 0 of ``"newton"``, relative to u: the steps (λI − H_F)⁻¹g_F with
        λ = max(0, λ_max(H_F)) + ν u (default 10⁻⁴, 10⁻²; module docstring).
      newton_expansions: the factors c > 1 of the steps c·Δ of ``"newton"`` (default 8).
      check_every: ascent steps per ``lax.while_loop`` iteration (≥ 1): the stopping test (one
        device→host sync on a GPU) runs every ``check_every`` steps; starts that stopped are
        frozen by masking, so the result does not depend on it.
    """

    n_dims: int
    capacity: int
    max_step: float = 1.0
    max_ascent_steps: int = 200
    tolerance: float = 1e-4
    radius_levels: int = 3
    radius_ratio: float = 0.25
    distinct_radius: float = 0.1
    bound: str = "posterior"
    gp_update: str = "rank_one"
    step: str = "auto"
    expansions: tuple[float, ...] = (8.0, 64.0)
    check_every: int = 4
    shifts: tuple[float, ...] = (1e-4, 1e-2)
    newton_expansions: tuple[float, ...] = (8.0,)

    def __post_init__(self) -> None:
        check_int("cgb.Config.n_dims", self.n_dims, 1)
        check_int("cgb.Config.capacity", self.capacity, 1)
        check_int("cgb.Config.max_ascent_steps", self.max_ascent_steps, 1)
        check_int("cgb.Config.radius_levels", self.radius_levels, 1)
        check_float("cgb.Config.max_step", self.max_step, 0.0)
        check_float("cgb.Config.tolerance", self.tolerance, 0.0, low_open=False)
        check_float("cgb.Config.radius_ratio", self.radius_ratio, 0.0, 1.0)
        if self.radius_ratio == 1.0:
            raise ValueError(f"cgb.Config.radius_ratio={self.radius_ratio!r} must be in (0, 1)")
        check_float("cgb.Config.distinct_radius", self.distinct_radius, 0.0)
        check_choice("cgb.Config.bound", self.bound, BOUNDS)
        check_choice("cgb.Config.step", self.step, STEPS)
        check_int("cgb.Config.check_every", self.check_every, 1)
        if not (
            isinstance(self.expansions, tuple)
            and all(isinstance(c, int | float) and type(c) is not bool and 1 < c < math.inf for c in self.expansions)
        ):
            raise ValueError(
                f"cgb.Config.expansions={self.expansions!r} must be a tuple of finite numbers > 1 (may be empty)"
            )
        if not (
            isinstance(self.shifts, tuple)
            and all(isinstance(c, int | float) and type(c) is not bool and 0 < c < math.inf for c in self.shifts)
        ):
            raise ValueError(f"cgb.Config.shifts={self.shifts!r} must be a tuple of finite numbers > 0 (may be empty)")
        if not (
            isinstance(self.newton_expansions, tuple)
            and all(
                isinstance(c, int | float) and type(c) is not bool and 1 < c < math.inf for c in self.newton_expansions
            )
        ):
            raise ValueError(
                f"cgb.Config.newton_expansions={self.newton_expansions!r} must be a tuple of finite numbers > 1 "
                "(may be empty)"
            )
        check_choice("cgb.Config.gp_update", self.gp_update, gp_lib.UPDATES)

    @property
    def gp(self) -> gp_lib.Config:
        """The :class:`mpjax.regression.gp.Config` of the reward model."""
        return gp_lib.Config(n_dims=self.n_dims, capacity=self.capacity, update=self.gp_update)

    @property
    def factors(self) -> tuple[float, ...]:
        """The step factors of the guaranteed step Δ evaluated per ascent step: 1 (Δ itself) first."""
        extra = {"expand": self.expansions, "newton": self.newton_expansions, "bound": ()}[self.rule]
        return (1.0, *extra)

    @property
    def n_candidates(self) -> int:
        """C, the candidate points evaluated per ascent step (the guaranteed step first)."""
        return len(self.factors) + (len(self.shifts) if self.rule == "newton" else 0)

    @property
    def rule(self) -> str:
        """The step rule in effect: ``step``, with ``"auto"`` → ``"newton"`` for d ≥ 2 and ``"expand"`` for d = 1."""
        if self.step == "auto":
            return "newton" if self.n_dims >= 2 else "expand"
        return self.step

    @property
    def radii(self) -> tuple[float, ...]:
        """The bound radii r_k = m · ratio^k, largest first."""
        return tuple(self.max_step * self.radius_ratio**k for k in range(self.radius_levels))


@pytree_dataclass
class Params:
    """Sweepable numbers of CGB.

    Attributes:
      low, high: (d,) the action box (low < high).
      gp: GP hyperparameters (σ_a², ℓ (d,), σ_s², prior mean), used by :func:`init`.
      exploration: () c ≥ 0 of M = μ + c σ (1 in the paper).
      nonfinite_reward: () the reward stored in place of a non-finite one.
    """

    low: jax.Array
    high: jax.Array
    gp: gp_lib.Params
    exploration: jax.Array
    nonfinite_reward: jax.Array


@pytree_dataclass
class State:
    """CGB state: the GP over the actions tried so far.

    Attributes:
      gp: the reward model (x (N_max, d), y (N_max,), count, Cholesky factor, α).
      nonfinite: () int32, non-finite rewards replaced so far.
      min_count: static, a lower bound on ``gp.count`` known at trace time (the initial data);
        ``ask`` needs it ≥ 1 inside ``jit``.
    """

    gp: gp_lib.State
    nonfinite: jax.Array
    min_count: int = static_field(default=0)

    @property
    def count(self) -> jax.Array:
        """() int32 N, the number of samples held."""
        return self.gp.count


@pytree_dataclass
class Model:
    """What one decision precomputes from the state (O(N_max³) once, shared by all ascents).

    Attributes:
      gp: the GP state (posterior and its gradients).
      lengthscale: (d,) ℓ.
      eta: (N_max, d) whitened data η_j = y_j/ℓ.
      eta_outer: (N_max, d²) the rows η_j η_jᵀ, flattened (for the Hessian of ``step="newton"``).
      mean_weight: (N_max,) |a_j| = σ_a² |α_j| (0 on unused slots).
      pair_weight: (N_max, N_max) |c_ij| (0 on unused slots).
      pair_offset: (N_max, N_max) ¼ Δ²_ij.
      mask: (N_max,) bool, slots in use.
      linv: (N_max, N_max) L⁻¹, the inverse Cholesky factor (posteriors by matmul, not by
        triangular solves: one GEMM per ascent step over all starts).
      mean_norm: () ‖μ − m‖_H = √(αᵀKα), the RKHS norm of the posterior mean.
      signal_var: () σ_a²;  noise_var: () σ_s² + jitter.
      exploration: () c.
      low, high: (d,) the box.
    """

    gp: gp_lib.State
    lengthscale: jax.Array
    eta: jax.Array
    eta_outer: jax.Array
    mean_weight: jax.Array
    pair_weight: jax.Array
    pair_offset: jax.Array
    mask: jax.Array
    linv: jax.Array
    mean_norm: jax.Array
    signal_var: jax.Array
    noise_var: jax.Array
    exploration: jax.Array
    low: jax.Array
    high: jax.Array


@pytree_dataclass
class Maxima:
    """The end points of the ascents from every slot.

    Attributes:
      x: (N_max, d) candidate maxima (the start itself for unused slots).
      merit, mean, std: (N_max,) M, μ, σ there (merit −∞ where invalid or non-finite).
      valid: (N_max,) bool, slot in use and finite merit.
      steps: (N_max,) int32 accepted steps.
      status: (N_max,) int32, why the ascent stopped: 0 tolerance, 1 rejected step, 2 step limit.
    """

    x: jax.Array
    merit: jax.Array
    mean: jax.Array
    std: jax.Array
    valid: jax.Array
    steps: jax.Array
    status: jax.Array


# ---------------------------------------------------------------------------------------
# Validation


def _check_box(params: Params, d: int) -> None:
    for name in ("low", "high"):
        shape = jnp.shape(getattr(params, name))
        if shape != (d,):
            raise ValueError(f"params.{name} has shape {shape}; allowed: ({d},), one bound per action dimension")
    lo, hi = concrete(params.low), concrete(params.high)
    if (
        lo is not None
        and hi is not None
        and not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(lo < hi))
    ):
        raise ValueError(f"params.low={lo!r}, params.high={hi!r}: the box must be finite with low < high")


def _check_in_box(name: str, x, params: Params) -> None:
    """ValueError if a concrete ``x`` (..., d) leaves the box (by more than 10⁻⁶ of its width)."""
    xv, lo, hi = concrete(x), concrete(params.low), concrete(params.high)
    if xv is None or lo is None or hi is None:
        return
    slack = 1e-6 * (hi - lo)
    bad = ~np.all((xv >= lo - slack) & (xv <= hi + slack), axis=-1)
    if np.any(bad) or not np.all(np.isfinite(xv)):
        raise ValueError(f"{name}={xv!r} lies outside the action box [{lo!r}, {hi!r}] (or is not finite)")


def _check_state(config: Config, state: State) -> None:
    shape = state.gp.x.shape
    if shape != (config.capacity, config.n_dims):
        raise ValueError(
            f"state.gp.x has shape {shape}; config wants (capacity, n_dims) = ({config.capacity}, {config.n_dims})"
        )


def default_params(
    config: Config, low: ArrayLike, high: ArrayLike, dtype: DTypeLike | None = None, **overrides: Any
) -> Params:
    """CGB parameters with the paper's and the spec's defaults.

    Args:
      config: static sizes (``n_dims`` = d).
      low, high: (d,) or scalars, the action box (low < high).
      dtype: float dtype (default: JAX's default float, float32 unless x64 is on).
      **overrides: any of ``signal_var`` (σ_a², default 0.75²), ``lengthscale`` (scalar or (d,),
        default 0.1 (high − low)), ``noise_var`` (σ_s², default 0.1²/12), ``mean`` (prior mean, 0),
        ``exploration`` (c, 1), ``nonfinite_reward`` (0).

    Returns:
      The parameters.
    """
    d = config.n_dims
    dtype = dtype or jnp.asarray(0.0).dtype
    lo = np.broadcast_to(np.asarray(low, np.float64), (d,)) if np.ndim(low) == 0 else np.asarray(low, np.float64)
    hi = np.broadcast_to(np.asarray(high, np.float64), (d,)) if np.ndim(high) == 0 else np.asarray(high, np.float64)
    if lo.shape != (d,) or hi.shape != (d,):
        raise ValueError(f"low, high have shapes {lo.shape}, {hi.shape}; allowed: () or ({d},)")
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(lo < hi)):
        raise ValueError(f"low={lo!r}, high={hi!r}: the box must be finite with low < high")
    allowed = (*_GP_FIELDS, "exploration", "nonfinite_reward")
    unknown = sorted(set(overrides) - set(allowed))
    if unknown:
        raise ValueError(f"default_params: unknown overrides {unknown}; allowed: {allowed}")
    gp_kw = {k: overrides[k] for k in _GP_FIELDS if k in overrides}
    gp_kw.setdefault("lengthscale", 0.1 * (hi - lo))
    gp_params = gp_lib.make_params(d, dtype=dtype, **gp_kw)
    for name, value in (("signal_var", gp_params.signal_var), ("noise_var", gp_params.noise_var)):
        v = float(value)
        if not (math.isfinite(v) and (v > 0 if name == "signal_var" else v >= 0)):
            raise ValueError(f"{name}={v!r} must be finite and {'> 0' if name == 'signal_var' else '≥ 0'}")
    ls = np.asarray(gp_params.lengthscale)
    if not np.all(np.isfinite(ls) & (ls > 0)):
        raise ValueError(f"lengthscale={ls!r} must be finite and > 0")
    c = float(overrides.get("exploration", 1.0))
    if not (math.isfinite(c) and c >= 0):
        raise ValueError(f"exploration={c!r} must be finite and ≥ 0")
    params = Params(
        low=jnp.asarray(lo, dtype),
        high=jnp.asarray(hi, dtype),
        gp=gp_params,
        exploration=jnp.asarray(c, dtype),
        nonfinite_reward=jnp.asarray(overrides.get("nonfinite_reward", 0.0), dtype),
    )
    _check_box(params, d)
    return params


# ---------------------------------------------------------------------------------------
# init / tell


def _sanitize_rewards(params: Params, y):
    finite = jnp.isfinite(y)
    return jnp.where(finite, y, params.nonfinite_reward), jnp.sum(~finite).astype(jnp.int32)


def init(config: Config, params: Params, x_init: ArrayLike | None = None, y_init: ArrayLike | None = None) -> State:
    """A CGB state, empty or holding initial (e.g. demonstrated) actions with their rewards.

    Algorithm 1's "store N initial points in Y and t" (paper §2.6: data with rewards enter the
    GP directly). Non-finite rewards are replaced by ``params.nonfinite_reward``.

    Args:
      config: static sizes.
      params: the box and the GP hyperparameters.
      x_init: (n0, d) initial actions inside the box, n0 ≤ capacity, or None.
      y_init: (n0,) their rewards, or None (both or neither).

    Returns:
      The state (``min_count`` = n0).
    """
    _check_box(params, config.n_dims)
    dtype = params.low.dtype
    if (x_init is None) != (y_init is None):
        raise ValueError("x_init and y_init must be given together (initial actions with their rewards) or not at all")
    if x_init is None:
        return State(gp=gp_lib.init(config.gp, params.gp), nonfinite=jnp.zeros((), jnp.int32), min_count=0)
    x_init, y_init = jnp.asarray(x_init, dtype), jnp.asarray(y_init, dtype)
    if x_init.ndim != 2 or x_init.shape[1] != config.n_dims:
        raise ValueError(f"x_init has shape {x_init.shape}; allowed: (n0, {config.n_dims})")
    _check_in_box("x_init", x_init, params)
    y, bad = _sanitize_rewards(params, y_init)
    state = gp_lib.condition(config.gp, params.gp, x_init, y)
    return State(gp=state, nonfinite=bad, min_count=int(x_init.shape[0]))


def tell(config: Config, params: Params, state: State, action: ArrayLike, reward: ArrayLike) -> State:
    """Add one tried action and its reward to the GP (a rank-one update, O(N_max²)).

    Jittable; a concrete action outside the box raises ``ValueError``. Inside ``jit`` a full
    buffer ignores the point (:func:`mpjax.regression.gp.add`).

    Args:
      config: static sizes.
      params: the box and ``nonfinite_reward``.
      state: the current state.
      action: (d,) the executed action.
      reward: () its reward (non-finite → ``params.nonfinite_reward``, counted).

    Returns:
      The state with N + 1 samples.
    """
    _check_state(config, state)
    action, reward = jnp.asarray(action), jnp.asarray(reward)
    if action.shape != (config.n_dims,):
        raise ValueError(f"action has shape {action.shape}; allowed: ({config.n_dims},)")
    if reward.shape != ():
        raise ValueError(f"reward has shape {reward.shape}; allowed: () (one reward)")
    _check_in_box("action", action, params)
    r, bad = _sanitize_rewards(params, reward.astype(state.gp.y.dtype))
    return dataclasses.replace(
        state, gp=gp_lib.add(config.gp, state.gp, action.astype(state.gp.x.dtype), r), nonfinite=state.nonfinite + bad
    )


# ---------------------------------------------------------------------------------------
# Merit, model, bounds


def merit(config: Config, params: Params, state: State, x: ArrayLike) -> jax.Array:
    """M(x) = μ(x) + c σ(x) (paper §2.3) at a batch of actions.

    Args:
      config: static sizes.
      params: ``exploration`` c.
      state: the GP.
      x: (..., d) actions.

    Returns:
      (...) merits.
    """
    _check_state(config, state)
    x = jnp.asarray(x)
    if x.ndim < 1 or x.shape[-1] != config.n_dims:
        raise ValueError(f"x has shape {x.shape}; allowed: (..., {config.n_dims})")
    flat = x.reshape(-1, config.n_dims)
    mean, var = gp_lib.predict(state.gp, flat)
    return (mean + params.exploration * jnp.sqrt(var)).reshape(x.shape[:-1])


def model(config: Config, params: Params, state: State) -> Model:
    """Precompute the per-Gaussian weights of μ and v for the bounds (O(N_max³), paper Alg. 1 "α and γ").

    Args:
      config: static sizes.
      params: box and ``exploration``.
      state: the GP.

    Returns:
      The :class:`Model` shared by all ascents of one decision.
    """
    _check_state(config, state)
    g = state.gp
    p = g.params
    mask = g.mask
    maskf = mask.astype(g.x.dtype)
    eta = g.x / p.lengthscale[None, :]
    eye = jnp.eye(config.capacity, dtype=g.x.dtype)
    linv = solve_triangular(g.chol, eye, lower=True)
    gamma = jnp.matmul(linv.T, linv, precision=_HIGHEST)  # Γ = C⁻¹ (paper Alg. 1)
    sq = jnp.sum(jnp.square(eta[:, None, :] - eta[None, :, :]), axis=-1)  # Δ²_ij
    pair = jnp.abs(gamma) * jnp.square(p.signal_var) * jnp.exp(-0.25 * sq)  # |c_ij| (spec §2.2)
    pair = pair * maskf[:, None] * maskf[None, :]
    kmat = p.signal_var * jnp.exp(-0.5 * sq) * maskf[:, None] * maskf[None, :]
    alpha = g.alpha * maskf
    mean_norm = jnp.sqrt(jnp.maximum(jnp.dot(alpha, jnp.matmul(kmat, alpha, precision=_HIGHEST)), 0.0))
    return Model(
        gp=g,
        lengthscale=p.lengthscale,
        eta=eta,
        eta_outer=(eta[:, :, None] * eta[:, None, :]).reshape(config.capacity, -1),
        mean_weight=p.signal_var * jnp.abs(g.alpha) * maskf,
        pair_weight=pair,
        pair_offset=0.25 * sq,
        mask=mask,
        linv=linv,
        mean_norm=mean_norm,
        signal_var=p.signal_var,
        noise_var=p.noise_var + g.jitter,
        exploration=params.exploration,
        low=params.low,
        high=params.high,
    )


def _h(w):
    """Spectral-norm profile of a unit Gaussian's Hessian: max(1, |w − 1|) e^{−w/2}."""
    return jnp.maximum(1.0, jnp.abs(w - 1.0)) * jnp.exp(-0.5 * w)


def _h_sup(rho, r, lam):
    """sup of h(λ‖δ‖²) over ‖δ‖ ∈ [max(0, ρ − r), ρ + r] (module docstring)."""
    lo = lam * jnp.square(jnp.maximum(rho - r, 0.0))
    hi = lam * jnp.square(rho + r)
    return jnp.maximum(_h(lo), _h(jnp.clip(3.0, lo, hi)))


def _merits(mdl: Model, xs):
    """M, μ, v, σ at a batch of actions xs (C, d), with the k and w = L⁻¹k that the gradient reuses.

    One (C, N) × (N, N) matrix product (paper §2.2; gp.py's formulas with L⁻¹).
    """
    g = mdl.gp
    p = g.params
    diff = xs[:, None, :] - g.x[None, :, :]  # (C, N, d)
    k = jnp.where(
        mdl.mask[None, :],
        p.signal_var * jnp.exp(-0.5 * jnp.sum(jnp.square(diff / mdl.lengthscale[None, None, :]), -1)),
        0.0,
    )  # (C, N)
    w = jnp.matmul(k, mdl.linv.T, precision=_HIGHEST)  # rows L⁻¹ k_x
    mean = p.mean + jnp.matmul(k, g.alpha, precision=_HIGHEST)
    var = jnp.maximum(p.signal_var - jnp.sum(jnp.square(w), -1), 0.0)
    std = jnp.sqrt(var)
    return mean + mdl.exploration * std, mean, var, std, diff, k, w


def _gradients(mdl: Model, diff, k, w, mean, var, std, hessian: bool = False):
    """(M, ∇_ξ M, v, ∇_ξ v, μ, σ) at one action from its :func:`_merits` row (diff (N, d), k, w (N,)).

    With ``hessian``, also ∇²_ξ M (d, d) as a seventh entry (module docstring, "Newton step").
    """
    g = mdl.gp
    beta = jnp.matmul(mdl.linv.T, w, precision=_HIGHEST)  # C⁻¹ k_x
    dk = -(diff / jnp.square(mdl.lengthscale)[None, :]) * k[:, None]  # ∇k = −W(x − y) k (paper §2.4)
    grad_mean = jnp.matmul(dk.T, g.alpha, precision=_HIGHEST)
    grad_var = -2.0 * jnp.matmul(dk.T, beta, precision=_HIGHEST)
    positive = std > 0
    safe_std = jnp.where(positive, std, 1.0)
    grad_std = jnp.where(positive, grad_var / (2.0 * safe_std), 0.0)
    c = mdl.exploration
    grad = (grad_mean + c * grad_std) * mdl.lengthscale  # ∇_ξ = ℓ ⊙ ∇_x
    grad_var_xi = grad_var * mdl.lengthscale
    out = (mean + c * std, grad, var, grad_var_xi, mean, std)
    if not hessian:
        return out
    # ∇²_ξ k_j = k_j (δ_j δ_jᵀ − I), δ_j = ξ − η_j; J = L⁻¹ ∇_ξ k (N, d), so ∇_ξ(‖w‖²) = 2 Jᵀw
    jac = jnp.matmul(mdl.linv, dk * mdl.lengthscale[None, :], precision=_HIGHEST)
    d = diff.shape[-1]
    eye = jnp.eye(d, dtype=diff.dtype)
    xi = diff[0] / mdl.lengthscale + mdl.eta[0]  # ξ (the slot-0 row of δ_j + η_j, for any slot)

    def weighted_outer(a):  # Σ_j a_j δ_j δ_jᵀ = Σa ξξᵀ − ξ bᵀ − b ξᵀ + Σ_j a_j η_j η_jᵀ,  b = Σ_j a_j η_j
        b = jnp.matmul(a, mdl.eta, precision=_HIGHEST)
        q = jnp.matmul(a, mdl.eta_outer, precision=_HIGHEST).reshape(d, d)
        return jnp.sum(a) * jnp.outer(xi, xi) - jnp.outer(xi, b) - jnp.outer(b, xi) + q

    ak, bk = g.alpha * k, beta * k
    hess_mean = weighted_outer(ak) - jnp.sum(ak) * eye
    hess_var = -2.0 * (
        jnp.matmul(jac.T, jac, precision=_HIGHEST) + weighted_outer(bk) - jnp.sum(bk) * eye
    )  # v = σ_a² − ‖w‖²
    hess_std = jnp.where(
        positive,
        hess_var / (2.0 * safe_std) - jnp.outer(grad_var_xi, grad_var_xi) / (4.0 * safe_std**3),
        0.0,
    )  # ∇²√v = ∇²v/(2√v) − ∇v∇vᵀ/(4v^{3/2})
    return (*out, hess_mean + c * hess_std)


def _posterior(mdl: Model, x, hessian: bool = False):
    """(M, ∇_ξ M, v, ∇_ξ v, μ, σ) at one action x (d,) (paper §2.2, §2.4); ∇²_ξ M appended with ``hessian``."""
    _, mean, var, std, diff, k, w = _merits(mdl, x[None, :])
    return _gradients(mdl, diff[0], k[0], w[0], mean[0], var[0], std[0], hessian)


def bounds(
    config: Config, mdl: Model, x: jax.Array, var: jax.Array, grad_var_norm: jax.Array, radius: jax.Array
) -> dict:
    """Curvature bounds of the ascent step on the whitened ball of radius r around x.

    ``config.bound == "superposition"`` (paper §2.4, module docstring): ``q_mean`` ≥ ‖∇²_ξ μ‖,
    ``q_var`` ≥ ‖∇²_ξ v‖, ``p_var`` ≤ v, ``g_var`` ≥ ‖∇_ξ v‖ on the ball and ``u`` ≥ ‖∇²_ξ M‖
    (spectral norms). ``"posterior"``: ``q_mean`` ≥ ‖∇²_ξ μ‖ on the ball and
    ``u`` ≥ λ_max(−∇²_ξ M) everywhere (the downward curvature only).

    Args:
      config: ``bound`` picks the form.
      mdl: the decision's :class:`Model`.
      x: (d,) the current action x_n.
      var: () v(x_n).
      grad_var_norm: () ‖∇_ξ v(x_n)‖.
      radius: (K,) radii r (whitened units).

    Returns:
      dict of (K,) arrays (the keys above).
    """
    xi = x / mdl.lengthscale
    dist2 = jnp.sum(jnp.square(xi[None, :] - mdl.eta), axis=-1)  # D_j (N,)
    rho = jnp.sqrt(dist2)
    r = radius[:, None]
    q_mean = jnp.sum(mdl.mean_weight[None, :] * _h_sup(rho[None, :], r, 1.0), axis=-1)  # Σ_j q_m(a_j G_j), paper §2.4
    s2, n2 = mdl.signal_var, mdl.noise_var
    if config.bound == "posterior":
        q_mean = jnp.minimum(q_mean, math.sqrt(3.0) * jnp.sqrt(s2) * mdl.mean_norm)  # RKHS bound
        u = q_mean + mdl.exploration * jnp.sqrt(3.0 * s2)  # −eᵀ∇²σ e ≤ √Var(∂²f) ≤ √(3σ_a²)
        return {"q_mean": q_mean, "u": u}
    # ‖ξ − η̄_ij‖² = ½(D_i + D_j) − ¼Δ²_ij (module docstring)
    pair_rho = jnp.sqrt(jnp.maximum(0.5 * (dist2[:, None] + dist2[None, :]) - mdl.pair_offset, 0.0))
    q_var = jnp.sum(mdl.pair_weight[None] * 2.0 * _h_sup(pair_rho[None], radius[:, None, None], 2.0), axis=(-2, -1))
    near = jnp.where(mdl.mask[None, :], jnp.exp(-jnp.square(jnp.maximum(rho[None, :] - r, 0.0))), 0.0)  # sup e^{−D_j}
    info = s2 * n2 / (n2 + s2 * jnp.sum(near, axis=-1))  # information bound
    taylor = var - grad_var_norm * radius - 0.5 * q_var * jnp.square(radius)
    p_var = jnp.maximum(jnp.maximum(taylor, info), _P_FLOOR * s2)
    g_var = grad_var_norm + q_var * radius
    root = jnp.sqrt(p_var)
    u = q_mean + mdl.exploration * (q_var / (2.0 * root) + jnp.square(g_var) / (4.0 * p_var * root))  # spec §2.4
    return {"q_mean": q_mean, "q_var": q_var, "p_var": p_var, "g_var": g_var, "u": u}


# ---------------------------------------------------------------------------------------
# Ascent


def _newton_steps(config: Config, mdl: Model, x, grad, hess, u):
    """The shifted Newton steps s_k = (λ_k I − H_F)⁻¹ g_F in ξ (module docstring), each truncated to ‖s_k‖ ≤ m.

    Args:
      x: (d,) the current action; grad: (d,) ∇_ξ M; hess: (d, d) ∇²_ξ M; u: () the bound of Δ.

    Returns:
      (K, d) steps in whitened units (0 where not finite), K = ``len(config.shifts)``.
    """
    free = ~(((x <= mdl.low) & (grad < 0)) | ((x >= mdl.high) & (grad > 0)))  # not pressed against a face
    h = jnp.where(free[:, None] & free[None, :], hess, 0.0) - jnp.diag(jnp.where(free, 0.0, 1.0))
    g = jnp.where(free, grad, 0.0)
    ev, vec = jnp.linalg.eigh(h)  # H_F = Q Λ Qᵀ (the active block is −I, decoupled, with g = 0 there)
    lam = jnp.maximum(ev[-1], 0.0) + jnp.asarray(config.shifts, x.dtype) * u  # (K,) λ_k ≥ ν_k u + max(0, λ_max)
    coef = jnp.matmul(vec.T, g, precision=_HIGHEST)[None, :] / (lam[:, None] - ev[None, :])
    steps = jnp.matmul(coef, vec.T, precision=_HIGHEST) * free[None, :].astype(x.dtype)  # (K, d)
    norm = jnp.linalg.norm(steps, axis=-1, keepdims=True)
    steps = steps * jnp.minimum(1.0, config.max_step / jnp.where(norm > 0, norm, 1.0))
    return jnp.where(jnp.all(jnp.isfinite(steps), axis=-1, keepdims=True), steps, 0.0)


def _proposal(config: Config, mdl: Model, x, post):
    """The candidate points from x: row 0 the guaranteed x_{n+1} of paper Eq. 2, then the others of ``config.rule``.

    Returns:
      (candidates (C, d) inside the box, the u and the radius of the guaranteed step).
    """
    _, grad, var, grad_var = post[:4]
    radius = jnp.asarray(config.radii, x.dtype)
    b = bounds(config, mdl, x, var, jnp.linalg.norm(grad_var), radius)
    gnorm = jnp.linalg.norm(grad)
    length = jnp.minimum(gnorm / b["u"], radius)  # s = g/u truncated to ‖s‖ ≤ r_k (paper Eq. 2)
    length = jnp.where(jnp.isfinite(length), length, 0.0)
    k = jnp.argmax(length)
    factors = jnp.asarray(config.factors, x.dtype)
    lengths = jnp.minimum(factors * length[k], config.max_step)  # c·Δ, still ‖·‖ ≤ m (row 0: Δ itself)
    unit = grad / jnp.where(gnorm > 0, gnorm, 1.0)  # 0 where g = 0
    step = lengths[:, None] * unit[None, :]  # in ξ
    if config.rule == "newton":
        step = jnp.concatenate([step, _newton_steps(config, mdl, x, grad, post[6], b["u"][k])], axis=0)
    cand = jnp.clip(x[None, :] + mdl.lengthscale[None, :] * step, mdl.low[None, :], mdl.high[None, :])  # ℓ ⊙ s
    return cand, b["u"][k], radius[k]


def _advance(config: Config, mdl: Model, x, post):
    """One step of the configured rule from x (with ``post`` = :func:`_posterior` at x), no acceptance test.

    The candidate of highest finite merit (the guaranteed step where none is finite), so with
    ``step="expand"`` or ``"newton"`` the best candidate that does not decrease M whenever one does not.

    Returns:
      (x_new (d,), its posterior tuple, u, radius, the guaranteed candidate (d,), the chosen index).
    """
    cand, u, radius = _proposal(config, mdl, x, post)
    merits, mean, v, std, diff, k, w = _merits(mdl, cand)
    j = jnp.argmax(jnp.where(jnp.isfinite(merits), merits, -jnp.inf)) if cand.shape[0] > 1 else 0
    post_new = _gradients(mdl, diff[j], k[j], w[j], mean[j], v[j], std[j], config.rule == "newton")
    return cand[j], post_new, u, radius, cand[0], j


def ascent_step(config: Config, mdl: Model, x: jax.Array) -> tuple[jax.Array, dict]:
    """One ascent step from x of the configured rule, without the acceptance test (for tests and diagnostics).

    Args:
      config: static settings (``step``, ``expansions``, the bound).
      mdl: the decision's :class:`Model`.
      x: (d,) the current action.

    Returns:
      (x_new (d,), info) with () entries ``merit`` M(x), ``merit_new`` M(x_new), ``u`` the
      curvature bound used, ``radius`` its region, ``step`` the whitened ‖x_new − x‖,
      ``gain_bound`` ½ u ‖Δ‖² with Δ the guaranteed (bound) step, a lower bound on
      M(x_new) − M(x) for every rule (module docstring), int32 ``candidate`` the chosen row
      (0: Δ) and ``factor``: the chosen c for the rows c·Δ (1: Δ), and for a Newton row of
      ``step="newton"`` the ratio ‖x_new − x‖/‖Δ‖ of the whitened step lengths (∞ if Δ = 0).
    """
    post = _posterior(mdl, x, config.rule == "newton")
    x_new, post_new, u, radius, guaranteed, j = _advance(config, mdl, x, post)
    ls = mdl.lengthscale
    step1 = jnp.linalg.norm((guaranteed - x) / ls)
    step = jnp.linalg.norm((x_new - x) / ls)
    n_factors = len(config.factors)
    nominal = jnp.asarray(config.factors, x.dtype)[jnp.minimum(j, n_factors - 1)]
    ratio = jnp.where(step1 > 0, step / jnp.where(step1 > 0, step1, 1.0), jnp.inf)
    return x_new, {
        "merit": post[0],
        "merit_new": post_new[0],
        "u": u,
        "radius": radius,
        "step": step,
        "gain_bound": 0.5 * u * jnp.square(step1),
        "candidate": jnp.asarray(j, jnp.int32),
        "factor": jnp.where(j < n_factors, nominal, ratio),
    }


def ascend(config: Config, mdl: Model, x0: jax.Array) -> tuple[jax.Array, dict]:
    """Monotone ascent of M from one start (paper Alg. 1 inner loop), a ``lax.while_loop``.

    Each iteration takes ``config.check_every`` steps (unrolled) before the stopping test; a
    start that stopped is frozen. Vmap over starts for many (the paper's parallel search).

    Args:
      config: static settings.
      mdl: the decision's :class:`Model`.
      x0: (d,) the start, inside the box.

    Returns:
      (x* (d,), info) with () ``merit``, ``mean``, ``std`` at x*, int32 ``steps`` (accepted)
      and int32 ``status`` (0 tolerance, 1 rejected step, 2 step limit).
    """
    x0 = jnp.clip(jnp.asarray(x0, mdl.gp.x.dtype), mdl.low, mdl.high)
    post0 = _posterior(mdl, x0, config.rule == "newton")

    def cond(carry):
        return carry[3] < 0

    def one(_, carry):
        x, post, steps, status = carry
        active = status < 0
        x_new, post_new, _, _, _, _ = _advance(config, mdl, x, post)
        ok = jnp.isfinite(post_new[0]) & (post_new[0] >= post[0])  # the float32 safeguard
        step = jnp.linalg.norm((x_new - x) / mdl.lengthscale)
        move = ok & active
        steps = steps + move.astype(jnp.int32)
        new_status = jnp.where(
            ~ok,
            STATUS_REJECTED,
            jnp.where(
                step < config.tolerance,
                STATUS_TOLERANCE,
                jnp.where(steps >= config.max_ascent_steps, STATUS_MAX_STEPS, -1),
            ),
        )
        status = jnp.where(active, new_status, status).astype(jnp.int32)
        x = jnp.where(move, x_new, x)
        post = jax.tree_util.tree_map(lambda a, b: jnp.where(move, a, b), post_new, post)
        return x, post, steps, status

    def body(carry):
        return jax.lax.fori_loop(0, config.check_every, one, carry, unroll=True)

    carry = (x0, post0, jnp.zeros((), jnp.int32), jnp.asarray(-1, jnp.int32))
    x, post, steps, status = jax.lax.while_loop(cond, body, carry)
    return x, {"merit": post[0], "mean": post[4], "std": post[5], "steps": steps, "status": status}


def maxima(config: Config, params: Params, state: State) -> Maxima:
    """Candidate maxima: the ascent from every slot, vmapped (paper Alg. 1, §2.4).

    Args:
      config: static settings.
      params: box and ``exploration``.
      state: the GP (its N used slots are the starts).

    Returns:
      :class:`Maxima` over the N_max slots (unused ones invalid).
    """
    mdl = model(config, params, state)
    x, info = jax.vmap(lambda x0: ascend(config, mdl, x0))(state.gp.x)
    valid = mdl.mask & jnp.isfinite(info["merit"])
    return Maxima(
        x=x,
        merit=jnp.where(valid, info["merit"], -jnp.inf),
        mean=info["mean"],
        std=info["std"],
        valid=valid,
        steps=info["steps"],
        status=info["status"],
    )


def _distances(config: Config, params: Params, state: State, found: Maxima):
    del config, params
    xi = found.x / state.gp.params.lengthscale[None, :]
    return jnp.sqrt(jnp.sum(jnp.square(xi[:, None, :] - xi[None, :, :]), axis=-1))


def converged(config: Config, params: Params, state: State, found: Maxima) -> tuple[jax.Array, jax.Array]:
    """The paper's convergence criterion (§4.1.2, spec §2.3): μ(x*) > the merit of every other maximum.

    Args:
      config: ``distinct_radius``.
      params: unused (kept for the signature convention).
      state: the GP (length scales).
      found: the candidates of :func:`maxima`.

    Returns:
      (converged () bool, merit_others () the highest merit of candidates farther than
      ``distinct_radius`` (whitened) from x*, −∞ if none).
    """
    best = jnp.argmax(found.merit)
    dist = _distances(config, params, state, found)[best]
    others = found.valid & (dist > config.distinct_radius)
    merit_others = jnp.max(jnp.where(others, found.merit, -jnp.inf))
    return found.valid[best] & (found.mean[best] > merit_others), merit_others


def ask(key: Key, config: Config, params: Params, state: State) -> tuple[jax.Array, dict]:
    """The next action: the best local maximum of M over ascents from all tried actions (paper Alg. 1).

    Jittable. Raises ``ValueError`` at trace time if the state may be empty (no initial data
    and, outside ``jit``, a count of 0): the ascent needs at least one start.

    Args:
      key: PRNG key (unused: CGB is deterministic; kept for the ask/tell convention).
      config: static settings.
      params: box and ``exploration``.
      state: the GP over the N ≥ 1 tried actions.

    Returns:
      (action (d,), info) with () entries: ``merit`` M(x*), ``mean`` μ(x*), ``std`` σ(x*),
      ``exploitation`` μ(x*)/M(x*), ``converged`` (bool) and ``merit_others`` (:func:`converged`),
      ``n_maxima`` distinct candidates, ``ascent_steps`` (mean over starts) and
      ``ascent_steps_max``, ``best_start`` (int32 slot), ``rejected`` and ``hit_max_steps``
      (starts stopped by a rejected step / by the step limit), ``nonfinite`` (used slots with a
      non-finite candidate merit), ``nonfinite_rewards`` (``state.nonfinite``).
    """
    del key
    _check_state(config, state)
    count = concrete(state.gp.count)
    if state.min_count < 1 and (count is None or int(count) < 1):
        raise ValueError(
            f"cgb.ask: the state has no data (count={count if count is None else int(count)}, min_count="
            f"{state.min_count}) and no initial points were given; pass x_init/y_init to init (or tell a "
            "point outside jit) so that the ascent has a start"
        )
    found = maxima(config, params, state)
    best = jnp.argmax(found.merit)
    action = found.x[best]
    ok, merit_others = converged(config, params, state, found)
    dist = _distances(config, params, state, found)
    idx = jnp.arange(config.capacity)
    better = (found.merit[None, :] > found.merit[:, None]) | (
        (found.merit[None, :] == found.merit[:, None]) & (idx[None, :] < idx[:, None])
    )
    shadowed = jnp.any(better & found.valid[None, :] & (dist < config.distinct_radius), axis=1)
    mask = state.gp.mask
    n = jnp.maximum(jnp.sum(mask), 1)
    m_best = found.merit[best]
    info = {
        "merit": m_best,
        "mean": found.mean[best],
        "std": found.std[best],
        "exploitation": found.mean[best] / m_best,  # paper §4.1.2
        "converged": ok,
        "merit_others": merit_others,
        "n_maxima": jnp.sum(found.valid & ~shadowed).astype(jnp.int32),
        "ascent_steps": jnp.sum(jnp.where(mask, found.steps, 0)) / n,
        "ascent_steps_max": jnp.max(jnp.where(mask, found.steps, 0)),
        "best_start": best.astype(jnp.int32),
        "rejected": jnp.sum(mask & (found.status == STATUS_REJECTED)).astype(jnp.int32),
        "hit_max_steps": jnp.sum(mask & (found.status == STATUS_MAX_STEPS)).astype(jnp.int32),
        "nonfinite": jnp.sum(mask & ~found.valid).astype(jnp.int32),
        "nonfinite_rewards": state.nonfinite,
    }
    return action, info
