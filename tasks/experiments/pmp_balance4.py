"""Reproduction ``pmp-balance4``: thesis Ch. 8, 4-link humanoid push recovery (Figs. 8.7–8.11).

Claims (thesis §8.8; spec part 3 §4 items 7–9):

* Fig. 8.9 — 20 trials, push 25 N·s, control noise σ = 10 N·m: PMP-CMA finds good policies at
  least 10× faster than DMP-CMA; final costs PMP 451 ± 212, DMP 993 ± 449; best policies PMP
  307, DMP 568; DMP-PI² never finds a policy that keeps balance.
* Fig. 8.10 — arm-target generalisation (the policy learned for φ_T^arm = 0; only the last
  via-point's arm angle (PMP) or the DMP's attractor changes): PMP valid for all 10 targets
  {3, 2.5, 2, 1.5, 1, 0.5, 0, −0.2, −0.4, −0.6}, DMP only for about [−0.2, 1].
* Fig. 8.11 — PMP with a learned LWR model (FIFO 10⁵) starts worse and reaches the known-model
  cost.

**Chosen** (the texts are silent; see also :mod:`mpjax.planning.pmp`, :mod:`mpjax.planning.aico`):

* Planning on the true model at the task's dt = 10 ms over T = 5 s (500 steps), Algorithm 2 with
  η = 0.5, tolerance 10⁻³ relative, at most 50 iterations. Precision of the PMP learners (plans,
  their task, CMA-ES over θ; ``MPJAX_PMP_BALANCE4_DTYPE`` = ``auto`` | ``float32`` | ``float64``):
  ``auto`` is float32 on a CPU and float64 elsewhere — AICO's ``sweep="auto"`` runs the
  parallel-in-time sweeps in float64 only (float32 needs the square-root form, which is
  sequential: on a GPU one 4-link generation of 20 trials then takes ≈ 5 s, 50 iterations at
  kernel-launch latency). The results record it (``plan_dtype``). The DMP learners run in float32
  everywhere; the LWR model's buffer and fits stay float32 (its inputs and outputs are cast).
  Torque limits: the switched penalty of Eq. 8.17 with w_u = 10⁻²; joint limits c^q with
  w_x = 10⁴ on the valid ranges shrunk by 0.05 rad (the knee's range starts at −0.05 rad,
  0.05 rad from upright: a plan that only touches it falls under noise).
* CMA starts from a hand-set θ₀: d[1] = 0.5 s, g[1] = (ankle 0, knee 0.2, hip −0.3, arm 0)
  (a slight crouch), log₁₀ r = 2 for angles and 0 for velocities, log₁₀ h = −5, in both
  phases; σ₀ = 0.1 on the normalised θ (exploration rate 0.1, §8.5). The DMPs start from w = 0
  and mid-range gains (:mod:`mpjax.planning.dmp_baseline`).
* Budget per trial: 3000 episodes (full), 30 (``--quick``, with 2 trials); the thesis' axis is
  not recoverable (spec §5 item 20). "Episodes to a good cost": first episode count at which
  the trials' mean best-so-far cost is ≤ 1.1 × DMP-CMA's final mean cost.
* Best policies (Figs. 8.7/8.8: "100 noisy roll-outs each"): each trial's best search point is
  re-evaluated on ``REEVAL_ROLLOUTS`` = 100 noisy rollouts (``reevaluated``), and the "best"
  claims use the best trial's re-evaluated mean. The learning curves' best-so-far values are
  minima over single noisy episodes and so biased low (a θ that falls in 15 % of its rollouts can
  show a balancing episode). The re-evaluation also splits eq. 8.6 into its terms: the fall and
  terminal-state term and the control term Σ uᵀH_E u, and gives the cost with the control term
  summed on a 1 ms grid (``cost_1ms``, the same torques: 10 × the control term at dt = 10 ms). The
  thesis does not give its time step; its best PMP cost, 307, is about what a balancing policy
  of ours costs with the sum on a 1 ms grid (one found in a 2-trial quick run, re-evaluated:
  no falls in 100 rollouts, 36.3 = 29.6 control + 6.7 terminal at 10 ms, 303 at 1 ms). The full
  study decides whether the thesis' cost scale is its time step. "PI² never finds a policy that
  keeps balance" is judged the same way, on each trial's learned weights (the mean w of the
  generation with the best episode, without exploration noise) over the 100 noisy rollouts: PI²'s
  best-so-far cost is its best single exploration episode w + ε, a sample and not a policy it
  returns (the 20-trial run at 7194338 has one such episode at 73 while every trial's weights fall
  in ≥ 99 % of the rollouts).
* ``--partial`` (``mpjax reproduce pmp-balance4 --partial``): learns nothing; reads each learner's
  finished generations from a copy of its checkpoint and judges only the claims whose learners
  have all finished (the LWR-model PMP at 50 of 214 generations on the 2026-12-25 GPU run leaves
  out Fig. 8.11's claim); the PMP and DMP learners must have started.
* Model learning: LWR on inputs [x, u] (12-D) predicting ẋ ≈ (x_{t+1} − x_t)/dt from the
  executed rollouts (steps before a fall; u the torque that reached the plant, control noise
  included: :func:`_transitions`), FIFO of 10⁵ samples
  (``--quick``: 5000), bandwidths 0.1 rad, 0.5 rad/s and 20 N·m per input (metric D = 1/h²),
  ridge 10⁻⁶; the planner's model is x + dt·ŷ(x, u), linearised with the local model's slope
  (the LWR Jacobian, thesis §8.4). The first generation plans with an empty model (ŷ = 0).
  Trials: ``MODEL_TRIALS`` = 5 in the full run (the thesis: 20). A budget: each of its
  generations plans λ = 14 problems per trial whose every AICO iteration linearises the model
  at 500 points against 10⁵ samples (2·10¹⁰ flops a plan and iteration, 0.34 s on one 2-core-host
  core). Measured on an H100 (c597b7a): 5.1 s a generation for 5 trials, 1091 s for the 214 —
  20 trials would take ≈ 70 min, more than a session's 30 min of device time, and their full
  buffers (170 MB) are too large to carry to the next session. ``--quick`` runs all its trials.
  The model check (:func:`_model_check`, in the report once the LWR model has finished) plans
  PMP-CMA's best θ on each final learned model: in the full run (7194338, 214 generations on an
  H100 and an H200) that θ costs 25 on the true model and 38000–50000 on every learned model,
  falling in all rollouts, with a kernel mass Σ w of 2·10⁻⁵–0.15 behind the models' predictions
  along its balancing trajectory — the buffers hold the falls the model's plans produce, not the
  balancing region, so Fig. 8.11's model never learns what it would need (the search is not
  the cause).

``--backend mjx``: every learner on the MJX twin ``balance-4link-mjx`` (tasks/mjx_tasks.py: the
analytic equations and RK4 scheme, the push as MJX's own velocity jump); report and runs
``pmp-balance4-mjx``. The PMP's planner linearises the twin's MJX physics
(:meth:`mpjax.sim.MirrorTask.dynamics`, unsaturated like the analytic planning model, by forward
mode through ``mjx.step``: :meth:`~mpjax.sim.MirrorTask.linearize`); the DMP's inverse dynamics
keep the analytic chain model (the "true model" of §8.7.2 is the same equations). Checked on the
2-core CPU: three AICO iterations from θ₀ cost 1178.67 on MJX vs 1178.69 on the analytic model
(float32), the DMP learners of ``--quick --trials 1`` run through. On a CPU the MJX linearisation
runs column by column (``vmap(jacfwd)`` deadlocks XLA's CPU thread pool there), 4.2 s for the
500 steps of one AICO iteration — a PMP generation takes minutes: the MJX study is a GPU job
(``vmap``).
"""

from __future__ import annotations

import contextlib
import os

import jax
import jax.numpy as jnp
import numpy as np

from mpjax import rollout as ro
from mpjax import sim
from mpjax.host.bench import commit, wall_by_device
from mpjax.host.claims import AtLeast, ClaimSpec, Holds, Ordering, Within, evaluate, table
from mpjax.host.report import Report
from mpjax.planning import aico, pmp
from mpjax.planning import dmp_baseline as db
from mpjax.regression import lwr
from mpjax.search import base, cmaes
from tasks import dmp_presets, registry
from tasks.experiments import BACKENDS, Experiment, ExperimentArgs, on_backend, register, twin_name
from tasks.experiments._ch8 import RUNS, Learner, curve_figure, learn, read_learned, read_trials, run_id, run_trials
from tasks.experiments._ch8 import speedup as learning_speedup

NAME = "pmp-balance4"
PAPER = {"final_pmp": 451.0, "final_dmp": 993.0, "best_pmp": 307.0, "best_dmp": 568.0}
ARM_TARGETS = (3.0, 2.5, 2.0, 1.5, 1.0, 0.5, 0.0, -0.2, -0.4, -0.6)
ARM = 3  # chain order: ankle, knee, hip, shoulder
LIMIT_MARGIN = 0.05
AICO_CONFIG = aico.Config(max_iterations=50)
LWR_BANDWIDTH = (0.1, 0.5, 20.0)  # per angle, velocity, torque input
MODEL_TRIALS = 5  # Fig. 8.11's trials in the full run (module docstring: a budget)
REEVAL_ROLLOUTS = 100  # Figs. 8.7/8.8: the best policies' costs over 100 noisy rollouts
FINE_DT = 1e-3  # the grid on which ``cost_1ms`` sums the control term (module docstring)
PLAN_DTYPES = ("auto", "float32", "float64")
FALL_COST = 2e3 * 0.5**2  # a fall 0.5 s before the end already costs 500; a fall near t = 0 ≈ 5·10⁴

# The claims, read from the results of :func:`run`: ``fig8_9`` as reported (per learner
# ``final_mean`` and ``best``; ``speedup``, ``episodes_pmp``, ``episodes_dmp``, ``threshold``) and
# ``valid``, the arm targets each method keeps (Fig. 8.10).
CLAIMS = table(
    ClaimSpec(
        "fig8.9-pmp-final",
        "final PMP-CMA cost (mean over trials)",
        PAPER["final_pmp"],
        Within(rel=0.5),
        ours=("fig8_9", "PMP-CMA", "final_mean"),
        miss_reason=lambda r: _pmp_final_reason(r["reevaluated"]["PMP-CMA"]),
    ),
    ClaimSpec(
        "fig8.9-dmp-final",
        "final DMP-CMA cost (mean over trials)",
        PAPER["final_dmp"],
        Within(rel=0.5),
        ours=("fig8_9", "DMP-CMA", "final_mean"),
        miss_reason=lambda r: _dmp_final_reason(r),
    ),
    ClaimSpec(
        "fig8.9-pmp-best",
        "best PMP policy (cost over 100 noisy rollouts)",
        PAPER["best_pmp"],
        Within(rel=0.5),
        ours=("reevaluated", "PMP-CMA", "best"),
        miss_reason=lambda r: _pmp_best_reason(r["reevaluated"]["PMP-CMA"]),
    ),
    ClaimSpec(
        "fig8.9-dmp-best",
        "best DMP policy (cost over 100 noisy rollouts)",
        PAPER["best_dmp"],
        Within(rel=0.5),
        ours=("reevaluated", "DMP-CMA", "best"),
        miss_reason="every DMP policy falls (fig8.9-dmp-final)",
    ),
    ClaimSpec(
        "fig8.9-order",
        "PMP-CMA ends better than DMP-CMA",
        "451 < 993",
        Ordering(("PMP-CMA", "DMP-CMA"), "<"),
        ours=lambda r: {k: r["fig8_9"][k]["final_mean"] for k in ("PMP-CMA", "DMP-CMA")},
        shown="{fig8_9[PMP-CMA][final_mean]:.0f} vs {fig8_9[DMP-CMA][final_mean]:.0f}",
    ),
    ClaimSpec(
        "fig8.9-speed",
        "PMP-CMA finds good policies ≥ 10× faster than DMP-CMA",
        "≥ 10×",
        Holds(AtLeast(10)),
        ours=("fig8_9", "speedup"),
        shown="{fig8_9[speedup]:.1f}× (episodes {fig8_9[episodes_pmp]:.0f} vs {fig8_9[episodes_dmp]:.0f} "
        "to ≤ {fig8_9[threshold]:.0f})",
    ),
    ClaimSpec(
        "fig8.9-pi2-falls",
        "DMP-PI2 never finds a policy that keeps balance",
        "always falls",
        Holds(AtLeast(FALL_COST, strict=True)),
        # the learned weights re-evaluated, as the best-policy claims are: PI²'s best-so-far cost is
        # its best single noisy episode w + ε, an exploration sample, not a policy it returns
        ours=("reevaluated", "DMP-PI2", "best"),
        shown=lambda r: (
            f"best PI2 policy {r['reevaluated']['DMP-PI2']['best']:.0f} over {REEVAL_ROLLOUTS} noisy rollouts, falls "
            f"{np.mean(r['reevaluated']['DMP-PI2']['fall_rate']):.0%} (a fall costs ≥ {FALL_COST:.0f}); best single "
            f"exploration episode {r['fig8_9']['DMP-PI2']['best']:.0f}"
        ),
        miss_reason=lambda r: _pi2_reason(r["reevaluated"]["DMP-PI2"]),
    ),
    ClaimSpec(
        "fig8.11-model",
        "PMP with a learned LWR model reaches the known-model cost (within 25 %)",
        "converges to the same cost",
        Ordering(("PMP-CMA (LWR model)", "PMP-CMA"), "<=", factor=1.25),
        ours=lambda r: {k: r["fig8_9"][k]["final_mean"] for k in ("PMP-CMA (LWR model)", "PMP-CMA")},
        shown="{fig8_9[PMP-CMA (LWR model)][final_mean]:.0f} vs {fig8_9[PMP-CMA][final_mean]:.0f}",
        miss_reason=lambda r: _model_reason(r),  # defined below
    ),
    ClaimSpec(
        "fig8.10-generalisation",
        "arm targets kept without falling: PMP all 10, DMP ≈ [−0.2, 1]",
        "PMP 10/10, DMP ≈ 4/10",
        Ordering(("PMP", "DMP")),
        ours="valid",
        shown="PMP {valid[PMP]}/10, DMP {valid[DMP]}/10",
    ),
)


def plan_dtype() -> str:
    """The PMP learners' precision: ``MPJAX_PMP_BALANCE4_DTYPE``, ``auto`` (default) resolved to
    float32 on a CPU backend and float64 elsewhere (module docstring)."""
    name = os.environ.get("MPJAX_PMP_BALANCE4_DTYPE", "auto")
    if name not in PLAN_DTYPES:
        raise ValueError(f"MPJAX_PMP_BALANCE4_DTYPE={name!r} is not known; allowed: {', '.join(PLAN_DTYPES)}")
    if name == "auto":
        return "float32" if jax.default_backend() == "cpu" else "float64"
    return name


def _dmp_final_reason(r: dict) -> str:
    re = r["reevaluated"]["DMP-CMA"]
    reason = (
        f"re-evaluated on {REEVAL_ROLLOUTS} noisy rollouts the final DMPs cost {re['mean']:.0f} (best "
        f"{re['best']:.0f}), falling in {np.mean(re['fall_rate']):.0%} of the rollouts"
    )
    if r.get("dmp_tracking", "gradient") == "gradient":  # runs before e14e899 recorded no method
        reason += (
            "; tracked by 25 projected-gradient steps of constrained inverse dynamics, which stay near clipped"
            " inverse dynamics on this chain (tasks/dmp_presets.py: with projected Newton DMP-CMA learns)"
        )
    return reason


def _pmp_final_reason(re: dict) -> str:
    i = int(np.argmin(re["cost"]))
    return (
        f"ours is far lower; re-evaluated on {REEVAL_ROLLOUTS} noisy rollouts the final policies cost "
        f"{re['mean']:.0f} on average (falls {np.mean(re['fall_rate']):.0%}) and the best {re['best']:.0f} "
        f"(control {re['control'][i]:.0f} + fall and terminal {re['terminal'][i]:.0f}, falls {re['fall_rate'][i]:.0%})"
    )


def _pmp_best_reason(re: dict) -> str:
    i = int(np.argmin(re["cost"]))
    return (
        f"the control term is {re['control'][i]:.1f} of {re['cost'][i]:.1f} at dt = 10 ms; the thesis does not give "
        f"its time step — summed on a 1 ms grid the same torques cost {re['cost_1ms'][i]:.0f} (paper 307)"
    )


def _pi2_reason(re: dict) -> str:
    falls = np.asarray(re["fall_rate"])
    return (
        f"the learned weights re-evaluated on {REEVAL_ROLLOUTS} noisy rollouts fall in {falls.mean():.0%} of them "
        f"(trials' range {falls.min():.0%}–{falls.max():.0%}; best mean cost {re['best']:.0f}): PI² finds weights "
        "that keep balance under the control noise, where the thesis' never do"
    )


def _model_reason(r: dict) -> str:
    model = r["fig8_9"]["PMP-CMA (LWR model)"]
    fill, spread = model.get("buffer_fill", float("nan")), model.get("buffer_torque_std", float("nan"))
    check = r.get("model_check")
    if check:  # the learned model, not the search: a θ known to balance, planned on it
        lerr, mass = np.mean(check["relative_error"]), np.mean(check["kernel_mass"])
        return (
            f"the learned models, not the search: PMP-CMA's best θ costs {check['true_model_cost']:.0f} planned on the "
            f"true model and {np.mean(check['learned_model_cost']):.0f} (falls "
            f"{100 * np.mean(check['learned_model_fall_rate']):.0f} %) planned on the {len(check['kernel_mass'])} "
            f"trials' final LWR models ({check['rollouts']} noisy rollouts each); along its execution the models "
            f"predict ẋ with a median relative error of {lerr:.2f} from a kernel mass of {mass:.2g} (Σ w; < 1: no "
            f"sample within a bandwidth); buffers {fill:.0f} transitions, torque inputs spread {spread:.3g} N·m"
        )
    reason = (
        f"the model's buffers hold {fill:.0f} transitions after {model['episodes']:.0f} episodes "
        f"({fill / model['episodes']:.1f} steps an episode: the plans on the model fall at once), "
        f"their torque inputs spread {spread:.3g} N·m"
    )
    if spread < 1e-6:
        reason += (
            " — the commanded torques were recorded: a planner on an empty model commands 0 and the model never"
            " saw a torque vary; the inputs are now the torques that reached the plant (control noise included)"
        )
    return reason


def make_task(backend: str = "analytic", **overrides):
    """The 4-link balancer on ``backend``: ``balance-4link`` or its MJX twin ``balance-4link-mjx``."""
    return registry.make(twin_name("balance-4link", backend), **overrides)


def setup(task):
    """(pmp config, bounds, planner dynamics, problem, aico params) for the 4-link balancer, in
    the task's dtype. The planner's dynamics: the analytic integrator, or on an MJX twin one
    control step of its MJX physics (:meth:`mpjax.sim.MirrorTask.dynamics`), which AICO
    linearises by autodiff through ``mjx.step``."""
    model = sim.analytic_task(task)
    chain = model.params.chain
    cfg = pmp.Config(n_state=8, n_control=4, n_steps=model.config.horizon, dt=model.config.dt)
    bounds = pmp.balance_bounds(cfg, chain.joint_low, chain.joint_high, dtype=chain.joint_low.dtype)

    def analytic_dynamics(x, u):
        return model.advance(model.derivative, x, u)

    dynamics = task.dynamics if isinstance(task, sim.MirrorTask) else analytic_dynamics
    inf = jnp.full((4,), jnp.inf)
    limits = aico.make_limits(
        8,
        4,
        u_low=-chain.torque_limit,
        u_high=chain.torque_limit,
        u_weight=1e-2,
        x_low=jnp.concatenate([chain.joint_low + LIMIT_MARGIN, -inf]),
        x_high=jnp.concatenate([chain.joint_high - LIMIT_MARGIN, inf]),
        x_weight=1e4,
    )
    # deterministic: upright with the push's velocity jump (jitted: an MJX twin's reset takes ~40 s eagerly)
    x0 = jax.jit(task.reset)(jax.random.PRNGKey(0)).x
    problem = pmp.Problem(x0=x0, final_state=jnp.zeros(8), limits=limits)
    return cfg, bounds, dynamics, problem, aico.default_params(8, damping=0.5, tolerance=1e-3)


def planner_linearization(task):
    """AICO's linearisation of the planner's model for :func:`mpjax.planning.pmp.make_evaluate`:
    None (autodiff of the analytic integrator) or an MJX twin's :meth:`mpjax.sim.MirrorTask.linearize`
    (its ``"auto"`` batching: column by column on a CPU, where ``vmap(jacfwd)`` through ``mjx.step``
    deadlocks XLA's thread pool)."""
    if not isinstance(task, sim.MirrorTask):
        return None
    return lambda _model, xs, us: task.linearize(xs, us)


def initial_theta(cfg, dtype=jnp.float32) -> pmp.Theta:
    return pmp.make_theta(cfg, 0.5, [[0.0, 0.2, -0.3, 0.0]], [[2.0] * 4 + [0.0] * 4] * 2, [[-5.0] * 4] * 2, dtype)


def _pmp_learner(task) -> Learner:
    cfg, bounds, dynamics, problem, ap = setup(task)
    ev = pmp.make_evaluate(task, cfg, bounds, AICO_CONFIG, ap, dynamics, 1, linearization=planner_linearization(task))
    return Learner(
        name="PMP-CMA",
        method="cmaes",
        n=cfg.n_search,
        mean=np.asarray(pmp.to_normalized(cfg, bounds, initial_theta(cfg, problem.x0.dtype))),
        sigma0=0.1,
        evaluate=lambda k, z: ev(k, z, problem)[0],
        bounds=base.make_bounds(0.0, 1.0, n=cfg.n_search),
    )


def _dmp_learners(task) -> tuple[Learner, Learner]:
    cfg, params = dmp_presets.balance_4link_setup(sim.analytic_task(task))
    cma = Learner(
        name="DMP-CMA",
        method="cmaes",
        n=cfg.n_params,
        mean=np.asarray(db.initial_mean(cfg)),
        sigma0=dmp_presets.EXPLORATION_RATE_BALANCE_4LINK,
        evaluate=db.make_evaluate(task, cfg, params, 1),
        bounds=db.search_bounds(cfg),
    )
    pi2_learner = Learner(
        name="DMP-PI2",
        method="pi2",
        n=cfg.n_weights,
        mean=np.asarray(db.pi2_initial_mean(cfg)),
        sigma0=0.0,
        evaluate=db.make_pi2_evaluate(task, cfg, params, db.pi2_sigma(cfg, dmp_presets.EXPLORATION_RATE_BALANCE_4LINK)),
        bounds=db.weight_bounds(cfg),
    )
    return cma, pi2_learner


# ---------------------------------------------------------------------------------------
# PMP with a learned LWR model (Fig. 8.11)


def lwr_model(dt: float, config: lwr.Config, params: lwr.Params):
    """The learned model F(x, u) = x + dt·ŷ([x, u]) of a buffer, and its batched linearisation.

    Returns ``(dynamics(buffer, x, u), linearization(buffer, xs (T, n), us (T, m)))``; the
    linearisation takes A = I + dt·J_x, B = dt·J_u from the local models' slopes J at all T
    points in one batched fit (thesis §8.4), a = F − A x − B u. The fits run in the buffer's
    dtype whatever the planner's (its queries are cast to it, the results back).
    """

    def fit(buffer, queries):
        out = lwr.fit_buffer(config, params, buffer, queries.astype(buffer.x.dtype))
        return jax.tree.map(lambda v: v.astype(queries.dtype), out)

    def dynamics(buffer, x, u):
        return x + dt * fit(buffer, jnp.concatenate([x, u])[None]).value[0]

    def linearization(buffer, xs, us):
        n = xs.shape[1]
        fit_ = fit(buffer, jnp.concatenate([xs, us], axis=1))
        A = jnp.eye(n, dtype=xs.dtype)[None] + dt * fit_.jacobian[:, :, :n]
        B = dt * fit_.jacobian[:, :, n:]
        f = xs + dt * fit_.value
        a = f - jnp.einsum("tij,tj->ti", A, xs) - jnp.einsum("tij,tj->ti", B, us)
        return A, B, a

    return dynamics, linearization


def lwr_setup(task):
    """(config, params, dynamics, linearization) of the learned model of Fig. 8.11: LWR on [x, u]
    (12-D) with :data:`LWR_BANDWIDTH` (metric D = 1/h²), ridge 10⁻⁶ (:func:`lwr_model`)."""
    lcfg = lwr.Config(n_inputs=12, query_chunk=512, data_chunk=1024)
    h = np.array([LWR_BANDWIDTH[0]] * 4 + [LWR_BANDWIDTH[1]] * 4 + [LWR_BANDWIDTH[2]] * 4)
    lparams = lwr.make_params(lcfg, 1.0 / h**2, ridge=1e-6)
    return (lcfg, lparams, *lwr_model(task.spec.dt, lcfg, lparams))


MODEL_CHECK_ROLLOUTS = 10  # noisy rollouts per plan in the model check (:func:`_model_check`)


def _model_check(task, curves: dict, key) -> dict:
    """Why the LWR-model PMP misses Fig. 8.11, split in two: PMP-CMA's best θ (its best trial,
    learned on the true model) planned on each LWR trial's final model and executed on the plant
    — the cost the learned model gives a θ known to balance — and the learned models' error
    along that θ's true-model execution: the relative error ‖ŷ − ẋ‖ / ‖ẋ‖ of the predicted state
    derivative and the kernel mass Σ w behind each prediction (< 1: no sample within about a
    bandwidth). Medians over the executed steps; means over the LWR trials."""
    cfg, bounds, dynamics, problem, ap = setup(task)
    lcfg, lparams, lwr_dynamics, lwr_linearization = lwr_setup(task)
    model = curves["PMP-CMA (LWR model)"]
    best = int(np.argmin(curves["PMP-CMA"]["best"][-1]))
    z = jnp.asarray(curves["PMP-CMA"]["best_x"][best], problem.x0.dtype)[None]
    k_true, k_model = jax.random.split(key)
    n = MODEL_CHECK_ROLLOUTS
    ev = pmp.make_evaluate(task, cfg, bounds, AICO_CONFIG, ap, dynamics, n, record="full")
    _, _, traj = ev(k_true, z, problem)
    inputs, targets, mask = _transitions(task, traj, pmp.rollout_keys(k_true, 1, n))
    keep = np.asarray(mask)  # the executed steps
    inputs, targets = inputs[keep], np.asarray(targets, np.float64)[keep]
    ev_model = pmp.make_evaluate(
        task, cfg, bounds, AICO_CONFIG, ap, lwr_dynamics, n, record="full", linearization=lwr_linearization
    )
    costs, errors, mass = [], [], []
    for i in range(int(np.asarray(model["buffers"].count).shape[0])):
        buffer = jax.tree.map(lambda a, i=i: a[i], model["buffers"])
        _, _, t = ev_model(k_model, z, problem.replace(model=buffer))
        costs.append(_cost_terms(task, t))
        fit = lwr.fit_buffer(lcfg, lparams, buffer, inputs.astype(buffer.x.dtype))
        err = np.linalg.norm(np.asarray(fit.value, np.float64) - targets, axis=-1) / np.linalg.norm(targets, axis=-1)
        errors.append(float(np.median(err)))
        mass.append(float(np.median(np.asarray(fit.weight_sum))))
    true = _cost_terms(task, traj)
    return {
        "theta_trial": best,
        "rollouts": n,
        "true_model_cost": true["cost"][0],
        "true_model_fall_rate": true["fall_rate"][0],
        "learned_model_cost": [c["cost"][0] for c in costs],
        "learned_model_fall_rate": [c["fall_rate"][0] for c in costs],
        "relative_error": errors,
        "kernel_mass": mass,
        "steps": int(targets.shape[0]),
    }


def _transitions(task, traj, keys):
    """(inputs (N, 12), targets (N, 8), mask (N,)) of a batch of full records (λ, n, T, ...).

    ``keys`` (λ, n, …): the rollouts' episode keys (:func:`mpjax.planning.pmp.rollout_keys`). The
    torque inputs are those that reached the plant — the commanded, clipped torque with the
    task's control noise, recomputed from the engine's keys (:func:`mpjax.rollout.environment_keys`)
    — not the commanded torque alone: a planner on an empty model commands u = 0 (its B is 0),
    and a model learned on those commands never sees a torque vary (the full run at c597b7a: every
    torque in the buffers 0, the LWR-model PMP falling within 4 steps for all 3000 episodes).
    """
    dt = task.spec.dt
    x = traj.states.x  # (λ, n, T, 8), the state before each step
    x_next = jnp.concatenate([x[..., 1:, :], traj.final_state.x[..., None, :]], axis=-2)
    n_steps = x.shape[-2]
    env_keys = jax.vmap(jax.vmap(lambda k: ro.environment_keys(k, n_steps)))(keys)  # (λ, n, T, …)
    u = jax.vmap(jax.vmap(jax.vmap(task.applied_control)))(env_keys, traj.actions)
    executed = ~traj.dones if traj.dones is not None else jnp.ones(x.shape[:-1], bool)
    # The last executed step's successor is the final state; a step after the end is masked.
    inputs = jnp.concatenate([x, u], axis=-1).reshape(-1, 12)
    targets = ((x_next - x) / dt).reshape(-1, 8)
    mask = executed.reshape(-1) & jnp.all(jnp.isfinite(targets), axis=-1)
    return inputs, targets, mask


def _buffer_stats(buffers) -> dict:
    """What the trials' final FIFO buffers hold: transitions (mean over trials) and the spread of
    their torque inputs (N·m, the std over each trial's samples, mean over trials)."""
    count = np.asarray(buffers.count)
    torques = np.asarray(buffers.x)[..., 8:]
    spread = [float(torques[i, : min(int(c), torques.shape[1])].std()) if c else 0.0 for i, c in enumerate(count)]
    return {"buffer_fill": float(count.mean()), "buffer_torque_std": float(np.mean(spread))}


def learn_with_model(
    task, trials: int, generations: int, seed: int, capacity: int, tag: str, partial: bool = False
) -> dict | None:
    """PMP-CMA planning on an LWR model learned online; resumable like :func:`_ch8.learn`.

    One generation is :func:`mpjax.search.base.generation` with the rollouts as its auxiliary
    output: all λ samples plan on the trial's current model, and the executed transitions are
    then appended to its FIFO buffer. ``partial``: learn nothing, read the generations finished so
    far (:func:`_ch8.read_trials`; None: not started).
    """
    cfg, bounds, _, problem, ap = setup(task)
    _, _, dynamics, linearization = lwr_setup(task)
    ev = pmp.make_evaluate(task, cfg, bounds, AICO_CONFIG, ap, dynamics, 1, record="full", linearization=linearization)
    method = base.METHODS.get("cmaes")
    ccfg = cmaes.Config(n=cfg.n_search)
    cparams = cmaes.default_params(ccfg, sigma0=0.1)
    box = base.make_bounds(0.0, 1.0, n=cfg.n_search)
    mean0 = pmp.to_normalized(cfg, bounds, initial_theta(cfg, problem.x0.dtype))

    def one(carry, key):
        search, buffer = carry
        with_model = problem.replace(model=buffer)  # all samples of a generation share the model

        def evaluate(k, z):
            costs, _, traj = ev(k, z, with_model)
            return costs, (traj, pmp.rollout_keys(k, z.shape[0], 1))

        search, metrics, (traj, keys) = base.generation(
            key, method, evaluate, ccfg, cparams, search, bounds=box, has_aux=True
        )
        inputs, targets, mask = _transitions(task, traj, keys)
        inputs, targets = inputs.astype(buffer.x.dtype), targets.astype(buffer.x.dtype)
        return (search, lwr.add_batch(buffer, inputs, targets, mask=mask)), metrics

    keys = jax.random.split(jax.random.PRNGKey(seed), trials)
    search0 = jax.vmap(lambda k: base.start(k, method, mean0, ccfg, cparams))(keys)
    buffers = jax.vmap(lambda _: lwr.init_buffer(capacity, 12, 8))(jnp.arange(trials))
    run_dir = RUNS / tag / "PMP-CMA-LWR" / run_id()
    config = {"trials": trials, "generations": generations, "seed": seed, "capacity": capacity, "commit": commit()}
    carry = (search0, buffers)
    read = read_trials if partial else run_trials
    out = read(jax.vmap(one), carry, trials, generations, seed, run_dir, config, chunk=1)
    if out is None:
        return None
    (_, buffers), curve = out
    return _buffer_stats(buffers) | {
        "buffers": buffers,  # the trials' final models (the model check; not written to the report)
        "capacity": capacity,
        "episodes": curve["evaluations"],
        "best": curve["best"],
        "wall_s": curve["wall_s"],
        "wall_segments": curve["wall_segments"],
        "generations": generations,
        "generations_done": curve["generations_done"],
    }


# ---------------------------------------------------------------------------------------


def precision(dtype: str):
    """The context the PMP learners run in: x64 enabled for ``dtype`` float64 (:func:`plan_dtype`)."""
    return jax.enable_x64(True) if dtype == "float64" else contextlib.nullcontext()


def episodes_per_trial(quick: bool) -> int:
    """Episodes per trial (module docstring)."""
    return 30 if quick else 3000


def run_name(backend: str) -> str:
    """The report's and the runs' name on ``backend``; the runs are under ``{run_name}-{trials}``."""
    return on_backend(NAME, backend)


def run(args: ExperimentArgs) -> Report:
    dtype = plan_dtype()
    with precision(dtype):
        return _run(args, dtype)


def _run(args: ExperimentArgs, dtype: str) -> Report:
    quick = args.quick
    trials = args.trials or (2 if quick else 20)
    episodes = episodes_per_trial(quick)
    # the PMP learners' task in their precision, the DMP learners' in float32 (module docstring)
    task = make_task(args.backend, dtype=dtype)
    task_dmp = make_task(args.backend, dtype="float32")
    name = run_name(args.backend)
    read = _learning_curves(task, task_dmp, trials, episodes, args.seed, quick, f"{name}-{trials}", args.partial)
    pending = _unfinished(read)
    # a partial report needs the PMP and DMP learners' points (re-evaluation, Fig. 8.10) and judges
    # only the claims whose learners have finished; the LWR model's curve is drawn as far as it got
    needed = [k for k in ("PMP-CMA", "DMP-CMA", "DMP-PI2") if read[k] is None]
    if needed:
        raise ValueError(
            f"--partial: {', '.join(needed)} of {name} not started under the runs folder; learn them first"
        )
    curves: dict[str, dict] = {k: c for k, c in read.items() if c is not None}
    finals = {k: c["best"][-1] for k, c in curves.items()}  # (trials,) final best-so-far costs
    data = {"fig8_9": _fig89_data(curves, finals), "plan_dtype": dtype}
    data["dmp_tracking"] = dmp_presets.balance_4link_setup(sim.analytic_task(task_dmp))[0].id_config.method
    data["backend"] = args.backend
    data["reevaluated"] = _reevaluate(task, task_dmp, curves, jax.random.PRNGKey(args.seed + 1))
    if "PMP-CMA (LWR model)" in curves and "PMP-CMA (LWR model)" not in pending:
        data["model_check"] = _model_check(task, curves, jax.random.PRNGKey(args.seed + 2))
    valid_pmp, valid_dmp = _generalisation(task, task_dmp, curves, finals, jax.random.PRNGKey(args.seed))
    data["fig8_10"] = {"targets": list(ARM_TARGETS), "pmp_valid": valid_pmp.tolist(), "dmp_valid": valid_dmp.tolist()}
    results = data | {"valid": {"PMP": int(valid_pmp.sum()), "DMP": int(valid_dmp.sum())}}
    figures = {"fig8_9": curve_figure({k: v for k, v in curves.items() if "LWR" not in k}, f"4-link, {trials} trials")}
    if "PMP-CMA (LWR model)" in curves:
        model = curves["PMP-CMA (LWR model)"]
        title = f"4-link, model learning ({trials} trials; LWR model {data['fig8_9']['PMP-CMA (LWR model)']['trials']}"
        if "PMP-CMA (LWR model)" in pending:
            title += f", {model['generations_done']} of {model['generations']} generations"
        figures["fig8_11"] = curve_figure({k: curves[k] for k in ("PMP-CMA", "PMP-CMA (LWR model)")}, title + ")")
    claims = [c for c in CLAIMS if not set(CLAIM_LEARNERS[c.id]) & set(pending)]
    data["pending"] = pending
    return Report(
        experiment=name,
        quick=quick,
        claims=evaluate(claims, results),
        summary_md=_summary(data, trials, episodes, quick),
        figures=figures,
        data=data,
        partial="; ".join(f"{k} ({v})" for k, v in pending.items()),
    )


LEARNERS = ("DMP-CMA", "DMP-PI2", "PMP-CMA", "PMP-CMA (LWR model)")  # the order a run learns them in


def learn_learner(
    name: str, task, task_dmp, trials: int, budget: int, seed: int, quick: bool, tag: str, partial: bool = False
) -> dict | None:
    """Learn (or resume, or read back when done) one of :data:`LEARNERS`' curves, ``budget``
    episodes per trial: the PMP learners on ``task``, the DMP learners on ``task_dmp``; runs under
    ``tag``. A run learns them in turn; ``scripts/pmp_balance4_learners.py`` learns chosen ones in
    parallel processes into the same run folders. ``partial``: learn nothing, read what the
    learner has finished (``generations_done`` of ``generations``); None when it has not started.

    Raises:
      ValueError: ``name`` is not one of :data:`LEARNERS`.
      mpjax.host.runloop.RunDirLocked: another process learns this learner.
    """
    if name not in LEARNERS:
        raise ValueError(f"learner={name!r} is not known; allowed: {', '.join(LEARNERS)}")
    if name == "PMP-CMA (LWR model)":
        capacity = 5000 if quick else 100_000
        gens = max(2, budget // cmaes.default_popsize(setup(task)[0].n_search))
        model_trials = trials if quick else min(trials, MODEL_TRIALS)
        return learn_with_model(task, model_trials, gens, seed, capacity, tag, partial=partial)
    if name == "PMP-CMA":
        learner, popsize = _pmp_learner(task), None
    else:
        learner = dict(zip(("DMP-CMA", "DMP-PI2"), _dmp_learners(task_dmp), strict=True))[name]
        popsize = 10 if name == "DMP-PI2" else None
    gens = max(2, budget // (popsize or cmaes.default_popsize(learner.n)))
    return (read_learned if partial else learn)(learner, trials, gens, seed, tag, chunk=5 if gens >= 50 else 1)


def _learning_curves(
    task, task_dmp, trials: int, budget: int, seed: int, quick: bool, tag: str, partial: bool = False
) -> dict[str, dict | None]:
    """Fig. 8.9 and 8.11: the three learners and PMP-CMA on a learned model (:func:`learn_learner`;
    ``partial``: what each has finished, None for one not started)."""
    # the DMP learners first: they need no GPU (20 trials × 3000 episodes ≈ 10 min each on one CPU
    # core), so a study can learn them on a CPU and resume on a GPU for the PMP learners
    curves = {k: learn_learner(k, task, task_dmp, trials, budget, seed, quick, tag, partial) for k in LEARNERS}
    return {k: curves[k] for k in ("PMP-CMA", "DMP-CMA", "DMP-PI2", "PMP-CMA (LWR model)")}  # the report's order


# the learners each claim reads (a partial report leaves out a claim whose learners have not finished)
CLAIM_LEARNERS = {
    "fig8.9-pmp-final": ("PMP-CMA",),
    "fig8.9-dmp-final": ("DMP-CMA",),
    "fig8.9-pmp-best": ("PMP-CMA",),
    "fig8.9-dmp-best": ("DMP-CMA",),
    "fig8.9-order": ("PMP-CMA", "DMP-CMA"),
    "fig8.9-speed": ("PMP-CMA", "DMP-CMA"),
    "fig8.9-pi2-falls": ("DMP-PI2",),
    "fig8.11-model": ("PMP-CMA (LWR model)", "PMP-CMA"),
    "fig8.10-generalisation": ("PMP-CMA", "DMP-CMA"),
}


def _unfinished(curves: dict[str, dict | None]) -> dict[str, str]:
    """Per learner that has not finished, how far it got (a partial report's ``pending``)."""
    out = {}
    for k, c in curves.items():
        if c is None:
            out[k] = "not started"
        elif c["generations_done"] < c["generations"]:
            out[k] = f"{c['generations_done']} of {c['generations']} generations"
    return out


def _fig89_data(curves: dict, finals: dict) -> dict:
    """Per learner the final costs' mean, std and best, the episodes and wall time; the speed-up."""
    out = {
        k: {
            "final_mean": float(np.mean(f)),
            "final_std": float(np.std(f)),
            "best": float(np.min(f)),
            "episodes": float(curves[k]["episodes"][-1]),
            "trials": int(np.size(f)),
            "wall_s": curves[k]["wall_s"],
            "wall_segments": curves[k].get("wall_segments", []),
        }
        for k, f in finals.items()
    }
    for k, c in curves.items():
        out[k] |= {s: c[s] for s in ("buffer_fill", "buffer_torque_std") if s in c}
    threshold, e_pmp, e_dmp, speedup = learning_speedup(curves)
    return out | {"threshold": threshold, "episodes_pmp": e_pmp, "episodes_dmp": e_dmp, "speedup": speedup}


def _cost_terms(task, traj) -> dict:
    """Per θ (leading axis) the means over its rollouts of eq. 8.6's terms, the fall rate and the
    cost with the control term summed on the ``FINE_DT`` grid."""
    control = -np.asarray(traj.rewards, np.float64).sum(-1).mean(-1)  # Σ_t uᵀH_E u (per-step rewards)
    terminal = -np.asarray(traj.terminal_reward, np.float64).mean(-1)  # fall + terminal-state terms
    fall_rate = np.asarray(traj.terminated).mean(-1)
    return {
        "cost": (control + terminal).tolist(),
        "control": control.tolist(),
        "terminal": terminal.tolist(),
        "fall_rate": fall_rate.tolist(),
        "cost_1ms": (terminal + control * float(task.spec.dt) / FINE_DT).tolist(),
    }


def _reevaluate(task, task_dmp, curves: dict, key) -> dict:
    """Each trial's best point of PMP-CMA (on ``task``), DMP-CMA and DMP-PI² (on ``task_dmp``) on
    ``REEVAL_ROLLOUTS`` noisy rollouts."""
    cfg, bounds, dynamics, problem, ap = setup(task)
    lin = planner_linearization(task)
    ev = pmp.make_evaluate(
        task, cfg, bounds, AICO_CONFIG, ap, dynamics, REEVAL_ROLLOUTS, record="full", linearization=lin
    )
    k_pmp, k_dmp = jax.random.split(key)
    _, _, traj = ev(k_pmp, jnp.asarray(curves["PMP-CMA"]["best_x"], problem.x0.dtype), problem)
    out = {"PMP-CMA": _cost_terms(task, traj)}
    dcfg, dparams = dmp_presets.balance_4link_setup(sim.analytic_task(task_dmp))
    dmp_x = np.asarray(curves["DMP-CMA"]["best_x"])
    trajs = [
        db.rollouts(k_dmp, task_dmp, dcfg, dparams, db.from_normalized(dcfg, jnp.asarray(x)), REEVAL_ROLLOUTS)
        for x in dmp_x
    ]
    out["DMP-CMA"] = _cost_terms(task, jax.tree.map(lambda *a: np.stack(a), *trajs))
    # PI²'s points are the weights w of the generation whose noisy episode (w + ε) was best,
    # executed here without the exploration noise, with its fixed gains
    k_pi2 = jax.random.fold_in(k_dmp, 1)
    trajs = [
        db.rollouts(
            k_pi2,
            task_dmp,
            dcfg,
            dparams,
            db.join(dcfg, jnp.reshape(w, (dcfg.n_dims, -1)), *db.PI2_GAINS),
            REEVAL_ROLLOUTS,
        )
        for w in np.asarray(curves["DMP-PI2"]["best_x"])
    ]
    out["DMP-PI2"] = _cost_terms(task, jax.tree.map(lambda *a: np.stack(a), *trajs))
    for r in out.values():
        r["best"] = float(np.min(r["cost"]))
        r["mean"] = float(np.mean(r["cost"]))
    return out


def _generalisation(task, task_dmp, curves: dict, finals: dict, key) -> tuple[np.ndarray, np.ndarray]:
    """Fig. 8.10: (10,) whether the best PMP and the best DMP keep balance for each arm target
    (noise-free execution of ``task`` / ``task_dmp``; only the final arm angle, resp. the DMP's
    attractor, changes)."""
    backend = "mjx" if isinstance(task, sim.MirrorTask) else "analytic"
    free = make_task(backend, control_noise_std=0.0, dtype=task.config.dtype)
    free_dmp = make_task(backend, control_noise_std=0.0, dtype=task_dmp.config.dtype)
    cfg, bounds, dynamics, problem, ap = setup(task)
    i_best = int(np.argmin(finals["PMP-CMA"]))
    theta = pmp.from_normalized(cfg, bounds, jnp.asarray(curves["PMP-CMA"]["best_x"][i_best]))
    dcfg, _ = dmp_presets.balance_4link_setup(sim.analytic_task(task_dmp))
    j_best = int(np.argmin(finals["DMP-CMA"]))
    theta_dmp = db.from_normalized(dcfg, jnp.asarray(curves["DMP-CMA"]["best_x"][j_best]))
    targets = jnp.asarray(ARM_TARGETS)

    @jax.jit
    def pmp_valid(target):
        goal = jnp.zeros(8).at[ARM].set(target)
        lin = planner_linearization(task)
        lin_xs = None if lin is None else (lambda xs, us: lin(None, xs, us))
        plan = pmp.plan(cfg, AICO_CONFIG, ap, theta, dynamics, problem.x0, goal, problem.limits, lin_xs)
        tr = ro.rollout(key, free, aico.controller_policy, plan.controller)
        return ~tr.terminated

    valid_pmp = np.array([bool(pmp_valid(t)) for t in targets])
    valid_dmp = []
    for t in ARM_TARGETS:
        gcfg, gparams = dmp_presets.balance_4link_setup(
            sim.analytic_task(free_dmp), goal=jnp.zeros(4, jnp.float32).at[ARM].set(t)
        )
        tr = db.rollouts(key, free_dmp, gcfg, gparams, theta_dmp, 1, record="summary")
        valid_dmp.append(not bool(np.asarray(tr.terminated)[0]))
    return valid_pmp, np.array(valid_dmp)


def _devices(segments: list[dict]) -> str:
    """'NVIDIA H100 80GB HBM3: 3 runs, 1091 s; cpu: 1 run, 0.1 s' from :mod:`._ch8`'s wall segments."""
    parts = wall_by_device(segments)
    return "; ".join(f"{d}: {len(v)} run{'s' * (len(v) > 1)}, {sum(v):.0f} s" for d, v in parts.items())


def _summary(data: dict, trials: int, budget: int, quick: bool) -> str:
    lines = [
        f"Trials: {trials}; {budget} episodes per trial{' (quick)' if quick else ''}; "
        f"PMP learners in {data.get('plan_dtype', 'float32')}.",
        "",
        "| learner | trials | final cost (mean ± std) | best | episodes | wall s | learned on |",
        "|---|---|---|---|---|---|---|",
    ]
    for k, r in data["fig8_9"].items():
        if isinstance(r, dict):
            lines.append(
                f"| {k} | {r.get('trials', trials)} | {r['final_mean']:.0f} ± {r['final_std']:.0f} | {r['best']:.0f} | "
                f"{r['episodes']:.0f} | {r['wall_s']:.1f} | {_devices(r.get('wall_segments', []))} |"
            )
    lines += [
        "",
        f"Each trial's best point re-evaluated on {REEVAL_ROLLOUTS} noisy rollouts (eq. 8.6 split into its "
        "terms; `cost at 1 ms`: the control term summed on a 1 ms grid, the same torques):",
        "",
        "| learner | cost (mean, best) | fall rate | control term | fall + terminal | cost at 1 ms (best) |",
        "|---|---|---|---|---|---|",
    ]
    for k, r in data["reevaluated"].items():
        i = int(np.argmin(r["cost"]))
        lines.append(
            f"| {k} | {r['mean']:.0f}, {r['best']:.0f} | {np.mean(r['fall_rate']):.2f} | "
            f"{np.mean(r['control']):.1f} | {np.mean(r['terminal']):.1f} | {r['cost_1ms'][i]:.0f} |"
        )
    f10 = data["fig8_10"]
    lines += [
        "",
        f"Arm targets {list(ARM_TARGETS)}: PMP valid {np.asarray(f10['pmp_valid']).astype(int).tolist()}, "
        f"DMP valid {np.asarray(f10['dmp_valid']).astype(int).tolist()}.",
    ]
    return "\n".join(lines)


register(
    Experiment(
        name=NAME,
        description="PMP (AICO + CMA) vs DMP on 4-link push recovery: Figs. 8.9–8.11",
        run=run,
        source="thesis Ch. 8 §8.8 (Figs. 8.7–8.11)",
        backends=BACKENDS,
        partial=True,
    )
)
