"""Reproduction ``pmp-via-point``: thesis Ch. 8, the 1-D via-point task (Figs. 8.3–8.5, Table 8.1).

Claims (thesis §8.8; spec part 3 §4 items 4–6, 8):

* Fig. 8.3 — the "optimal" PMP (hand-set θ of Table 8.1, planned by AICO, exact for this LQG
  task) scores 1173 ± 596 over 1000 noisy rollouts (σ = 20), an imitation-fitted DMP with
  optimised gains 1286 ± 556; the PMP's trial-to-trial variance is minimal at the via-point.
* Fig. 8.4 — learning curves over 15 trials, noise-free and σ = 20 (each evaluation the mean of
  20 rollouts): PMP-CMA needs about 10× fewer episodes; with noise it ends at 1034 vs DMP-CMA
  1876; PI²-DMP is worse than CMA-DMP; the best learned policies re-evaluated on 1000 rollouts
  score PMP 1190 ± 584, DMP 1478 ± 837.
* Table 8.1 — the learned first via-point with noise: d[1] ≈ 0.29 ± 0.01, g[1] ≈ −0.23 ± 0.05.
* Fig. 8.5 — goal generalisation: with goals φ_T ∈ {1.5, 1.25, 1, 0.75, 0.5} and the same θ the
  PMP still passes its via-point, the DMP (new point attractor) does not.

**Chosen** (the texts are silent): Table 8.1 gives only the first phase of the optimal θ; its
final phase (r[2], h[2]) is chosen by a short CMA search over those three numbers with the
first phase fixed (mean cost of 200 noisy rollouts, common random numbers). As a second
reference, AICO planning on the *extrinsic* cost itself gives the exact LQG optimum of this
task. Why the optimal PMP misses the thesis' 1173 (issue 24 item 2; the full run's
``phase2_sweep``): on a grid over the whole box of Table 8.4 for phase 2 (1287 points, 200
common rollouts) no phase 2 gets near it under our reading of Eq. 8.3 (best ≈ 1670, +57 % from
the LQG optimum on the same rollouts, 1064) nor the literal one (≈ 4100); the in-phase pull
towards g[1] (R[1]·Δt = 10³ per step on (φ + 0.2)²) is what costs. With the in-phase factor
weakened to Δt^1.5 the best phase 2 scores +4 % (≈ the thesis' +5 %), with Δt² +1.4 %, with no
in-phase state cost the LQG optimum itself (r[2] = [10⁵, 10⁴], h[2] = 10^−2.25: the extrinsic
weights) — so the thesis' number fits a far weaker in-phase cost than its text's 1/Δt ratio
at the via-point weight that Table 8.1 implies; we keep the text's ratio.

The imitation DMP imitates the optimal PMP's noise-free trajectory (ridge regression,
the preset's τ = 0.1, basis centres equally spaced in time — with the learners' phase-spaced
centres no weights reproduce it) and its gains (k_pos, k_vel) are chosen on a grid over
[0, 100]² by the mean cost of 200 noisy rollouts. This "best
available" DMP tracks with the feed-forward ÿ (q̈_des = ÿ + k_pos e + k_vel ė): with the
thesis' feedback-only law and gains ≤ 100 the tracking lags the fast approach to the goal and
the final-velocity term 10⁴ φ̇_T² dominates (≈ 8.7·10³; reported beside it). The learned DMPs
(Fig. 8.4) use the thesis' law without feed-forward. "Episodes to a
good cost": the episodes after which the trials' mean best-so-far cost is first within 10 %
of DMP-CMA's final mean cost (a cost both reach). Budgets: 10⁴ episodes without noise and
2·10⁵ with noise per trial (the thesis' x-axes); PI² gets the same episodes as CMA (one noisy
rollout per sample, so 2·10⁴ updates of 10 with noise; until 2026-12-24 it was capped at 2000
updates, a tenth of CMA's episodes). ``--quick``: 3 trials, 1/40 of the budgets, 100 evaluation rollouts.

**Spreads** (issue 24 item 5): every claim on a mean is judged on its 95 % interval — over the
trials for the learning results (final costs, d[1], g[1]), over the 1000 noisy rollouts for a
fixed policy's cost — so a verdict that one seed's draw decides is reported as seed-sensitive.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from mpjax import rollout as ro
from mpjax.host.claims import AtLeast, ClaimSpec, Holds, Ordering, Spread, Within, evaluate, table
from mpjax.host.report import Report
from mpjax.planning import aico, pmp
from mpjax.planning import dmp_baseline as db
from mpjax.primitives import dmp
from mpjax.search import base, cmaes
from tasks import dmp_presets, registry
from tasks.experiments import Experiment, ExperimentArgs, register
from tasks.experiments._ch8 import Learner, curve_figure, learn
from tasks.experiments._ch8 import speedup as learning_speedup

NAME = "pmp-via-point"
PAPER = {
    "optimal_pmp": (1173.0, 596.0),
    "imitation_dmp": (1286.0, 556.0),
    "final_pmp_noise": 1034.0,
    "final_dmp_noise": 1876.0,
    "best_pmp_1000": (1190.0, 584.0),
    "best_dmp_1000": (1478.0, 837.0),
    "d1": 0.29,
    "g1": -0.23,
}
TABLE_8_1 = dict(durations=0.3, via_points=-0.2, log_r1=(5.0, 0.0), log_h1=-2.3)
GOALS = (1.5, 1.25, 1.0, 0.75, 0.5)


def _over_trials(results, setting: str, name: str) -> Spread:
    """A learner's final costs over the trials of a setting."""
    return Spread.of(results[f"fig8_4_{setting}"][name]["final"])


def _over_rollouts(pair, n: int) -> Spread:
    """A fixed policy's cost ``[mean, std]`` over ``n`` noisy rollouts (NumPy's std, ddof = 0)."""
    return Spread(pair[0], pair[1], int(n))


def _learning_claims(setting: str) -> tuple[ClaimSpec, ...]:
    """Fig. 8.4's claims of one setting ("no-noise" or "noise"), read from ``results["fig8_4_<setting>"]``."""
    key = f"fig8_4_{setting}"
    return (
        ClaimSpec(
            f"fig8.4-{setting}-speed",
            "PMP-CMA reaches a good cost about 10× faster than DMP-CMA",
            "≈ 10×",
            Holds(AtLeast(3.0)),
            ours=(key, "speedup"),
            shown=lambda r: (
                f"{r[key]['speedup']:.1f}× (episodes {r[key]['episodes_pmp']:.0f} vs "
                f"{r[key]['episodes_dmp']:.0f} to ≤ {r[key]['threshold']:.0f})"
            ),
        ),
        ClaimSpec(
            f"fig8.4-{setting}-pi2",
            "DMP-PI2 ends worse than DMP-CMA",
            "PI2 worse",
            Ordering(("DMP-PI2", "DMP-CMA")),
            ours=lambda r: {k: _over_trials(r, setting, k) for k in ("DMP-PI2", "DMP-CMA")},
            miss_reason=lambda r: (
                f"PI² ({r[key]['DMP-PI2']['episodes']:.0f} episodes) ends below CMA "
                f"({r[key]['DMP-CMA']['episodes']:.0f}) on the same budget"
            ),
        ),
    )


# The claims, read from the results of :func:`run`: the reported data (``fig8_3``,
# ``fig8_4_<setting>``, ``best_learned``) and ``variance`` (var φ at 0.2, 0.3, 0.4 s of the optimal
# PMP) and ``deviation`` (max |φ(0.3) − via-point| over the new goals, PMP and DMP).
CLAIMS = table(
    ClaimSpec(
        "fig8.3-pmp-mean",
        "optimal PMP (Table 8.1 θ), mean cost over noisy rollouts",
        PAPER["optimal_pmp"][0],
        Within(rel=0.15),
        ours=lambda r: _over_rollouts(r["fig8_3"]["pmp_cost"], r["fig8_3"]["n_eval"]),
        miss_reason=lambda r: _phase2_reason(r),
    ),
    ClaimSpec(
        "fig8.3-dmp-mean",
        "imitation-fitted DMP with optimised gains, mean cost",
        PAPER["imitation_dmp"][0],
        Within(rel=0.15),
        ours=lambda r: _over_rollouts(r["fig8_3"]["imitation_dmp_cost"], r["fig8_3"]["n_eval"]),
        miss_reason="it imitates our optimal PMP's trajectory, whose own cost misses (fig8.3-pmp-mean)",
    ),
    ClaimSpec(
        "fig8.3-order",
        "the optimal PMP beats the best imitation DMP",
        "1173 < 1286",
        Ordering(("PMP", "DMP"), "<"),
        ours=lambda r: {
            "PMP": _over_rollouts(r["fig8_3"]["pmp_cost"], r["fig8_3"]["n_eval"]),
            "DMP": _over_rollouts(r["fig8_3"]["imitation_dmp_cost"], r["fig8_3"]["n_eval"]),
        },
        miss_reason=lambda r: _order_reason(r),
    ),
    ClaimSpec(
        "fig8.3-variance",
        "PMP variance has a local minimum at the via-point (0.3 s)",
        "minimal at t_v",
        Ordering((("0.2 s", "0.4 s"), "0.3 s")),
        ours="variance",
        shown="var(0.2 s) {variance[0.2 s]:.2e}, var(0.3 s) {variance[0.3 s]:.2e}, var(0.4 s) {variance[0.4 s]:.2e}",
    ),
    _learning_claims("no-noise"),
    ClaimSpec(
        "fig8.4-no-noise-final",
        "final PMP-CMA and DMP-CMA costs are similar",
        "similar",
        Ordering(("PMP-CMA", "DMP-CMA"), "<=", factor=1.5),
        ours=lambda r: {k: _over_trials(r, "no-noise", k) for k in ("PMP-CMA", "DMP-CMA")},
    ),
    _learning_claims("noise"),
    ClaimSpec(
        "fig8.4-noise-pmp-final",
        "final PMP-CMA cost (20-rollout estimate)",
        PAPER["final_pmp_noise"],
        Within(rel=0.15),
        ours=lambda r: _over_trials(r, "noise", "PMP-CMA"),
    ),
    ClaimSpec(
        "fig8.4-noise-dmp-final",
        "final DMP-CMA cost (20-rollout estimate)",
        PAPER["final_dmp_noise"],
        Within(rel=0.25),
        ours=lambda r: _over_trials(r, "noise", "DMP-CMA"),
        miss_reason=(
            "the basis centres: equally spaced in s (the thesis' words; s(0.5 s) = e⁻⁵ leaves two centres after "
            "0.2 s) CMA ends in local optima (15 trials: 5783 with noise, 2561 without); equally spaced in time "
            "1309 and 735 (thesis 1876, ≈ PMP) — scripts/dmp_centres_via_point.py, "
            "results/compare/dmp-centres-via-point.json"
        ),
    ),
    ClaimSpec(
        "fig8.4-best-pmp",
        "best learned PMP re-evaluated (mean cost)",
        PAPER["best_pmp_1000"][0],
        Within(rel=0.15),
        ours=lambda r: _over_rollouts(r["best_learned"]["pmp"], r["best_learned"]["n_eval"]),
    ),
    ClaimSpec(
        "fig8.4-best-dmp",
        "best learned DMP re-evaluated (mean cost)",
        PAPER["best_dmp_1000"][0],
        Within(rel=0.25),
        ours=lambda r: _over_rollouts(r["best_learned"]["dmp"], r["best_learned"]["n_eval"]),
        miss_reason="the DMP-CMA learning miss (fig8.4-noise-dmp-final) carried to its best policy",
    ),
    ClaimSpec(
        "table8.1-d1",
        "learned d[1] with noise (mean over trials)",
        PAPER["d1"],
        Within(abs=0.03),
        ours=lambda r: Spread.of(r["best_learned"]["d1_trials"]),
    ),
    ClaimSpec(
        "table8.1-g1",
        "learned g[1] with noise (mean over trials)",
        PAPER["g1"],
        Within(abs=0.1),
        ours=lambda r: Spread.of(r["best_learned"]["g1_trials"]),
    ),
    ClaimSpec(
        "fig8.5-generalisation",
        "new goals: the PMP keeps passing its via-point, the DMP does not",
        "PMP passes, DMP misses",
        Ordering(("PMP", "DMP"), "<"),
        ours="deviation",
        shown="max distance of φ(0.3) from the via-point: PMP {deviation[PMP]:.3f}, DMP {deviation[DMP]:.3f}",
    ),
)


def _pmp_setup(task):
    cfg = pmp.Config(n_state=2, n_control=1, n_steps=task.config.horizon, dt=task.config.dt)
    bounds = pmp.via_point_task_bounds(cfg)
    dynamics = lambda x, u: task.advance(task.derivative, x, u)  # noqa: E731  (the true model)
    return cfg, bounds, dynamics


def _problem(goal: float = 1.0) -> pmp.Problem:
    return pmp.Problem(x0=jnp.zeros(2), final_state=jnp.array([goal, 0.0]), limits=None)


def _pmp_learner(task, n_rollouts: int) -> Learner:
    cfg, bounds, dynamics = _pmp_setup(task)
    ev = pmp.make_evaluate(task, cfg, bounds, aico.Config(), aico.default_params(2), dynamics, n_rollouts)
    problem = _problem()
    return Learner(
        name="PMP-CMA",
        method="cmaes",
        n=cfg.n_search,
        mean=np.full(cfg.n_search, 0.5, np.float32),
        sigma0=0.1,  # thesis §8.5: PMP exploration rate 0.1
        evaluate=lambda k, z: ev(k, z, problem)[0],
        bounds=base.make_bounds(0.0, 1.0, n=cfg.n_search),
        rollouts_per_sample=n_rollouts,
    )


def _dmp_learners(task, n_rollouts: int) -> tuple[Learner, Learner]:
    cfg, params = dmp_presets.via_point_setup(task)
    cma = Learner(
        name="DMP-CMA",
        method="cmaes",
        n=cfg.n_params,
        mean=np.asarray(db.initial_mean(cfg)),
        sigma0=dmp_presets.EXPLORATION_RATE_VIA_POINT,  # 0.05, the best found (thesis §8.5)
        evaluate=db.make_evaluate(task, cfg, params, n_rollouts),
        bounds=db.search_bounds(cfg),
        rollouts_per_sample=n_rollouts,
    )
    pi2_learner = Learner(
        name="DMP-PI2",
        method="pi2",
        n=cfg.n_weights,
        mean=np.asarray(db.pi2_initial_mean(cfg)),
        sigma0=0.0,
        evaluate=db.make_pi2_evaluate(task, cfg, params, db.pi2_sigma(cfg, dmp_presets.EXPLORATION_RATE_VIA_POINT)),
        bounds=db.weight_bounds(cfg),
        rollouts_per_sample=1,
    )
    return cma, pi2_learner


# ---------------------------------------------------------------------------------------
# Fig. 8.3: the best available policies


def _pmp_rollouts(task, theta, key, n, goal=1.0):
    cfg, _, dynamics = _pmp_setup(task)
    prob = _problem(goal)
    plan = pmp.plan(cfg, aico.Config(), aico.default_params(2), theta, dynamics, prob.x0, prob.final_state)
    traj = ro.rollout_batch(ro.episode_keys(key, n), task, aico.controller_policy, plan.controller, record="full")
    return plan, traj


def _positions(traj) -> np.ndarray:
    """(B, T + 1) φ_t of a batch of full records (the final state appended)."""
    phi = np.asarray(traj.observations[..., 0])
    return np.concatenate([phi, np.asarray(traj.final_state.x[..., :1])], axis=-1)


def _table_8_1_theta(cfg, log_r2, log_h2) -> pmp.Theta:
    """θ with Table 8.1's first phase and the final phase's log10 r[2] (2,), h[2] (1,)."""
    return pmp.make_theta(
        cfg,
        TABLE_8_1["durations"],
        TABLE_8_1["via_points"],
        jnp.stack([jnp.asarray(TABLE_8_1["log_r1"]), log_r2]),
        jnp.stack([jnp.asarray([TABLE_8_1["log_h1"]]), log_h2]),
    )


def _final_phase_search(task, key, n_rollouts=200) -> pmp.Theta:
    """Choose r[2], h[2] of the optimal θ (Table 8.1 fixes the first phase) by CMA on the noisy task
    (the mean cost of ``n_rollouts`` rollouts with common random numbers)."""
    cfg, bounds, dynamics = _pmp_setup(task)
    lo, hi = pmp.to_vector(bounds.low), pmp.to_vector(bounds.high)

    def theta_of(z):
        r2 = lo[4:6] + z[:2] * (hi[4:6] - lo[4:6])
        h2 = lo[7:8] + z[2:3] * (hi[7:8] - lo[7:8])
        return _table_8_1_theta(cfg, r2, h2)

    def cost(z):
        theta = theta_of(z)
        prob = _problem()
        plan = pmp.plan(cfg, aico.Config(), aico.default_params(2), theta, dynamics, prob.x0, prob.final_state)
        traj = ro.rollout_batch(ro.episode_keys(key, n_rollouts), task, aico.controller_policy, plan.controller)
        return -jnp.mean(traj.episode_return)

    ccfg = cmaes.Config(n=3)
    result = jax.jit(
        lambda k: base.minimize(
            k,
            "cmaes",
            cost,
            jnp.full(3, 0.5),
            ccfg,
            cmaes.default_params(ccfg, sigma0=0.2),
            60,
            bounds=base.make_bounds(0.0, 1.0, n=3),
        )
    )(key)
    return theta_of(result.best_x)


# Readings of Eq. 8.3's state cost for the phase-2 sweep: (name, in-phase factor, via-point factor)
# on (x − g[i])ᵀR[i](x − g[i]). The text fixes the ratio (the via-point step × 1/Δt); "integrated"
# (ours) is the only scale at which Table 8.1's θ puts the extrinsic 10⁵ on the via-point; the
# weaker in-phase factors keep that and show how much in-phase pull the thesis' 1173 allows.
PHASE2_READINGS = (
    ("literal (R in phase, R/Δt at the via-point)", 1.0, 100.0),
    ("integrated (R·Δt in phase, R at the via-point; ours)", 1e-2, 1.0),
    ("R·Δt^1.5 in phase, R at the via-point", 1e-3, 1.0),
    ("R·Δt² in phase, R at the via-point", 1e-4, 1.0),
    ("R·Δt³ in phase, R at the via-point", 1e-6, 1.0),
    ("via-point only (no in-phase state cost)", 0.0, 1.0),
)
# the grid over Table 8.4's bounds of phase 2 (log10): r[2] position, r[2] velocity, h[2]
PHASE2_GRID = (np.linspace(0.0, 6.0, 13), np.linspace(-6.0, 4.0, 11), np.linspace(-4.0, -2.0, 9))


def _phase2_sweep(task, key, n_rollouts: int = 200) -> dict:
    """Issue 24 item 2: with Table 8.1's first phase fixed, the mean cost (``n_rollouts`` noisy
    rollouts, common random numbers) of every phase 2 on :data:`PHASE2_GRID` — the whole box of
    Table 8.4 — under each reading of :data:`PHASE2_READINGS`: whether any phase 2 in the bounds
    gives the thesis' 1173, and which reading could."""
    cfg, _, dynamics = _pmp_setup(task)
    prob = _problem()
    keys = ro.episode_keys(key, n_rollouts)
    a, b, c = np.meshgrid(*PHASE2_GRID, indexing="ij")
    log_r2 = jnp.asarray(np.stack([a.ravel(), b.ravel()], axis=1), jnp.float32)
    log_h2 = jnp.asarray(c.ravel()[:, None], jnp.float32)

    def cost(r2, h2, scales):
        theta = _table_8_1_theta(cfg, r2, h2)
        states, controls = pmp.initial_trajectory(cfg, theta, prob.x0, prob.final_state)
        intrinsic = pmp.make_cost(cfg, theta, prob.final_state, state_scales=scales)
        plan = aico.solve(aico.Config(), aico.default_params(2), dynamics, intrinsic, prob.x0, states, controls)
        traj = ro.rollout_batch(keys, task, aico.controller_policy, plan.controller)
        return -jnp.mean(traj.episode_return)

    grid_costs = jax.jit(jax.vmap(cost, in_axes=(0, 0, None)))  # one program for every reading
    readings = []
    for name, in_phase, via in PHASE2_READINGS:
        costs = np.asarray(grid_costs(log_r2, log_h2, (jnp.float32(in_phase), jnp.float32(via))))
        best = int(np.nanargmin(costs))
        readings.append(
            {
                "reading": name,
                "in_phase": in_phase,
                "via_point": via,
                "min_cost": float(costs[best]),
                "argmin_log_r2": np.asarray(log_r2[best]).tolist(),
                "argmin_log_h2": float(log_h2[best, 0]),
                "nonfinite": int(np.sum(~np.isfinite(costs))),
            }
        )
    return {
        "grid_points": int(log_r2.shape[0]),
        "n_rollouts": n_rollouts,
        "lqg_optimum_same_rollouts": float(_lqg_optimum(task, key, n_rollouts).mean()),
        "readings": readings,
    }


def _sweep_minima(r) -> dict | None:
    """The phase-2 sweep's best cost per in-phase factor (full runs only; None without a sweep)."""
    sweep = r.get("phase2_sweep")
    return {row["in_phase"]: row["min_cost"] for row in sweep["readings"]} if sweep else None


def _phase2_reason(r) -> str:
    """The fig8.3-pmp-mean miss, with the sweep's numbers where the full run made them."""
    f3 = r["fig8_3"]
    text = (
        f"Table 8.1 gives phase 1 only; with our best phase 2 the PMP scores {f3['pmp_cost'][0]:.0f}, "
        f"the task's exact LQG optimum is {f3['lqg_optimum_cost'][0]:.0f}: the thesis' 1173 is "
        f"{1173 / f3['lqg_optimum_cost'][0] - 1:+.0%} from the optimum"
    )
    sweep, by = r.get("phase2_sweep"), _sweep_minima(r)
    if not sweep:
        return text + ", its phase 2 is not given"
    return (
        text + f"; no phase 2 in Table 8.4's bounds reaches it ({sweep['grid_points']} on a grid, the same "
        f"{sweep['n_rollouts']} rollouts each, LQG optimum on them {sweep['lqg_optimum_same_rollouts']:.0f}): "
        f"best {by[1e-2]:.0f} (ours), {by[1.0]:.0f} (literal); a weaker in-phase pull than the text's 1/Δt "
        f"ratio would: R·Δt^1.5 {by[1e-3]:.0f}, R·Δt² {by[1e-4]:.0f}, via-point only {by[0.0]:.0f}"
    )


def _order_reason(r) -> str:
    """The fig8.3-order miss: it follows from the PMP's cost under our reading of Eq. 8.3."""
    f3 = r["fig8_3"]
    text = (
        f"follows from fig8.3-pmp-mean: the DMP imitates our PMP's mean trajectory and scores "
        f"{f3['imitation_dmp_cost'][0]:.0f} against its {f3['pmp_cost'][0]:.0f}; the thesis' PMP (1173) is "
        f"{1173 / f3['lqg_optimum_cost'][0] - 1:+.0%} from the LQG optimum {f3['lqg_optimum_cost'][0]:.0f}"
    )
    by = _sweep_minima(r)
    if by:
        text += f", which a weaker in-phase pull (R·Δt^1.5) reaches: {by[1e-3]:.0f} on the sweep's rollouts"
    return text


def _lqg_optimum(task, key, n):
    """AICO on the extrinsic cost itself (exact for this LQG task): the optimal controller's score."""
    p, via_step = task.params, task.config.via_step
    horizon = task.config.horizon

    def extrinsic(x, u, t):
        c = p.control_weight * jnp.sum(u**2)
        c = c + jnp.where(t == via_step, p.via_weight * (x[0] - p.via_goal) ** 2, 0.0)
        final = p.final_weight * (x[1] ** 2 + p.final_position_factor * (x[0] - p.final_goal) ** 2)
        return c + jnp.where(t == horizon, final, 0.0)

    dynamics = lambda x, u: task.advance(task.derivative, x, u)  # noqa: E731
    plan = aico.solve(
        aico.Config(),
        aico.default_params(2),
        dynamics,
        extrinsic,
        jnp.zeros(2),
        jnp.zeros((horizon + 1, 2)),
        jnp.zeros((horizon, 1)),
    )
    traj = ro.rollout_batch(ro.episode_keys(key, n), task, aico.controller_policy, plan.controller)
    return -np.asarray(traj.episode_return)


def _imitation_dmp(task, pmp_positions, key, n_eval=200, feedforward=True):
    """DMP fitted to the PMP's noise-free trajectory; gains by grid search on the noisy task.

    Time-spaced basis centres: with the phase-spaced ones only two centres cover t > 0.2 s and
    no weights reproduce the trajectory (see :mod:`mpjax.planning.dmp_baseline`)."""
    cfg, params = dmp_presets.via_point_setup(task, centers="time", feedforward=feedforward)
    demo = jnp.asarray(pmp_positions)[:, None]  # (T + 1, 1)
    fitted = dmp.imitate(cfg.dmp, demo, dt=task.config.dt, tau=float(params.dmp.tau), method="ridge")
    grid = np.linspace(0.0, 100.0, 11)
    kp, kv = np.meshgrid(grid, grid, indexing="ij")
    thetas = jax.vmap(lambda a, b: db.join(cfg, fitted.weights, a[None], b[None]))(
        jnp.asarray(kp.ravel(), jnp.float32), jnp.asarray(kv.ravel(), jnp.float32)
    )
    evaluate = jax.jit(db.make_evaluate(task, cfg, params, n_eval, normalized=False))
    costs = np.asarray(evaluate(key, thetas))
    best = int(np.argmin(costs))
    return thetas[best], cfg, params, (float(kp.ravel()[best]), float(kv.ravel()[best]))


# ---------------------------------------------------------------------------------------


def run(args: ExperimentArgs) -> Report:
    quick = args.quick
    trials = args.trials or (3 if quick else 15)
    n_eval = 100 if quick else 1000
    scale = 40 if quick else 1
    key = jax.random.PRNGKey(args.seed)
    k_opt, k_dmp, k_eval = jax.random.split(key, 3)
    noisy = registry.make("via-point")
    free = registry.make("via-point", control_noise_std=0.0)
    via = noisy.config.via_step

    data = {}
    data["fig8_3"], (phi_opt, phi_imit) = _best_available(noisy, free, k_opt, k_dmp, k_eval, n_eval)
    if not quick:  # issue 24 item 2 (seconds; the quick run, in CI, keeps to the claims' inputs)
        data["phase2_sweep"] = _phase2_sweep(noisy, k_opt)
    curves, figures = {}, {}
    for setting, task, n_rollouts, budget in (("no-noise", free, 1, 10_000), ("noise", noisy, 20, 200_000)):
        curves[setting] = _learning_curves(task, n_rollouts, budget // scale, trials, args.seed, setting)
        figures[f"fig8_4_{setting}"] = curve_figure(curves[setting], f"via-point, {setting} ({trials} trials)")
        data[f"fig8_4_{setting}"] = _learning_data(curves[setting])
    data["best_learned"], theta_best, theta_dmp = _best_learned(noisy, curves["noise"], k_eval, n_eval)
    phi_pmp, phi_dmp = _goal_generalisation(free, theta_best, theta_dmp, k_eval)
    data["fig8_5"] = {"goals": list(GOALS), "phi_pmp": phi_pmp.tolist(), "phi_dmp": phi_dmp.tolist()}

    var_pmp = np.asarray(data["fig8_3"]["variance_pmp"])
    results = data | {
        "variance": {"0.2 s": var_pmp[20], "0.3 s": var_pmp[via], "0.4 s": var_pmp[40]},
        "deviation": {  # of φ(0.3 s) from the via-point over the new goals: the PMP's own g[1], the task's
            "PMP": float(np.abs(phi_pmp[:, via] - float(theta_best.via_points[0, 0])).max()),
            "DMP": float(np.abs(phi_dmp[:, via] - noisy.params.via_goal).max()),
        },
    }
    figures["fig8_3"] = _fig83(data["fig8_3"]["variance_pmp"], data["fig8_3"]["variance_dmp"], phi_opt, phi_imit)
    figures["fig8_5"] = _fig85(phi_pmp, phi_dmp)
    summary = _summary(data, trials, quick)
    return Report(
        experiment=NAME, quick=quick, claims=evaluate(CLAIMS, results), summary_md=summary, figures=figures, data=data
    )


def _best_available(noisy, free, k_opt, k_dmp, k_eval, n_eval: int) -> tuple[dict, tuple[np.ndarray, np.ndarray]]:
    """Fig. 8.3: the optimal PMP, the exact LQG optimum and the imitation DMPs on ``n_eval`` noisy rollouts.

    Returns:
      the reported data and the first 100 rollouts' positions (100, T + 1) of the PMP and the DMP.
    """
    theta_opt = _final_phase_search(noisy, k_opt)
    _, traj_free = _pmp_rollouts(free, theta_opt, k_opt, 1)
    _, traj_opt = _pmp_rollouts(noisy, theta_opt, k_eval, n_eval)
    c_opt = -np.asarray(traj_opt.episode_return)
    c_lqg = _lqg_optimum(noisy, k_eval, n_eval)
    theta_imit, dcfg, dparams, gains = _imitation_dmp(noisy, _positions(traj_free)[0], k_dmp)
    traj_imit = db.rollouts(k_eval, noisy, dcfg, dparams, theta_imit, n_eval, record="full")
    c_imit = -np.asarray(traj_imit.episode_return)
    theta_pd, pcfg, pparams, gains_pd = _imitation_dmp(noisy, _positions(traj_free)[0], k_dmp, feedforward=False)
    c_imit_pd = -np.asarray(db.rollouts(k_eval, noisy, pcfg, pparams, theta_pd, n_eval, record="full").episode_return)
    phi_opt, phi_imit = _positions(traj_opt), _positions(traj_imit)
    data = {
        "optimal_theta": {k: np.asarray(v).tolist() for k, v in vars(theta_opt).items()},
        "pmp_cost": [float(c_opt.mean()), float(c_opt.std())],
        "lqg_optimum_cost": [float(c_lqg.mean()), float(c_lqg.std())],
        "imitation_dmp_cost": [float(c_imit.mean()), float(c_imit.std())],
        "imitation_dmp_gains": gains,
        "imitation_dmp_without_feedforward_cost": [float(c_imit_pd.mean()), float(c_imit_pd.std())],
        "imitation_dmp_without_feedforward_gains": gains_pd,
        "n_eval": n_eval,
        "variance_pmp": phi_opt.var(axis=0).tolist(),
        "variance_dmp": phi_imit.var(axis=0).tolist(),
    }
    return data, (phi_opt[:100], phi_imit[:100])


def _learning_curves(task, n_rollouts: int, budget: int, trials: int, seed: int, setting: str) -> dict[str, dict]:
    """Fig. 8.4: PMP-CMA, DMP-CMA and DMP-PI² for ``budget`` episodes per trial (PI² at most 2000 updates)."""
    curves = {}
    pmp_l = _pmp_learner(task, n_rollouts)
    dmp_l, pi2_l = _dmp_learners(task, n_rollouts)
    for learner, popsize in (
        (pmp_l, cmaes.default_popsize(pmp_l.n)),
        (dmp_l, cmaes.default_popsize(dmp_l.n)),
        (pi2_l, 10),
    ):
        gens = max(2, budget // (popsize * learner.rollouts_per_sample))  # the same episodes for every learner
        chunk = 1 if gens < 100 else 20 if gens < 5000 else 200
        curves[learner.name] = learn(learner, trials, gens, seed, f"{NAME}-{setting}-{trials}", chunk=chunk)
    return curves


def _learning_data(curves: dict) -> dict:
    """Per learner the final costs' mean and std over trials, wall time and episodes; the speed-up."""
    finals = {k: c["best"][-1] for k, c in curves.items()}
    threshold, e_pmp, e_dmp, speedup = learning_speedup(curves)
    return {
        name: {
            "final_mean": float(np.mean(f)),
            "final_std": float(np.std(f)),
            "final": np.asarray(f, dtype=float).tolist(),  # per trial: the claims judge their spread
            "wall_s": curves[name]["wall_s"],
            "episodes": float(curves[name]["episodes"][-1]),
        }
        for name, f in finals.items()
    } | {"threshold": threshold, "episodes_pmp": e_pmp, "episodes_dmp": e_dmp, "speedup": speedup}


def _best_learned(noisy, curves: dict, key, n_eval: int) -> tuple[dict, pmp.Theta, object]:
    """The best learned PMP and DMP (noise) re-evaluated on ``n_eval`` rollouts; Table 8.1's d[1], g[1].

    Returns:
      the reported data, the best PMP's θ and the best DMP's parameters.
    """
    cfg, bounds, _ = _pmp_setup(noisy)
    i_best = int(np.argmin(curves["PMP-CMA"]["best"][-1]))
    theta_best = pmp.from_normalized(cfg, bounds, jnp.asarray(curves["PMP-CMA"]["best_x"][i_best]))
    _, traj = _pmp_rollouts(noisy, theta_best, key, n_eval)
    c_pmp_best = -np.asarray(traj.episode_return)
    dcfg, dparams = dmp_presets.via_point_setup(noisy)
    j_best = int(np.argmin(curves["DMP-CMA"]["best"][-1]))
    theta_dmp = db.from_normalized(dcfg, jnp.asarray(curves["DMP-CMA"]["best_x"][j_best]))
    c_dmp_best = -np.asarray(db.rollouts(key, noisy, dcfg, dparams, theta_dmp, n_eval, record="full").episode_return)
    thetas = jax.vmap(lambda z: pmp.from_normalized(cfg, bounds, z))(jnp.asarray(curves["PMP-CMA"]["best_x"]))
    d1, g1 = np.asarray(thetas.durations[:, 0]), np.asarray(thetas.via_points[:, 0, 0])
    data = {
        "pmp": [float(c_pmp_best.mean()), float(c_pmp_best.std())],
        "dmp": [float(c_dmp_best.mean()), float(c_dmp_best.std())],
        "d1": [float(d1.mean()), float(d1.std())],
        "g1": [float(g1.mean()), float(g1.std())],
        "d1_trials": d1.astype(float).tolist(),
        "g1_trials": g1.astype(float).tolist(),
        "n_eval": n_eval,
        "log_r": np.asarray(thetas.log_r).mean(0).tolist(),
        "log_h": np.asarray(thetas.log_h).mean(0).tolist(),
    }
    return data, theta_best, theta_dmp


def _goal_generalisation(free, theta_best, theta_dmp, key) -> tuple[np.ndarray, np.ndarray]:
    """Fig. 8.5: (goals, T + 1) noise-free positions of the PMP (new final state) and the DMP (new attractor)."""
    phi_pmp, phi_dmp = [], []
    for goal in GOALS:
        _, tr = _pmp_rollouts(free, theta_best, key, 1, goal)
        phi_pmp.append(_positions(tr)[0])
        gcfg, gparams = dmp_presets.via_point_setup(free, goal=jnp.array([goal]))
        phi_dmp.append(_positions(db.rollouts(key, free, gcfg, gparams, theta_dmp, 1, record="full"))[0])
    return np.array(phi_pmp), np.array(phi_dmp)


def _summary(data, trials, quick):
    f3, b = data["fig8_3"], data["best_learned"]
    lines = [
        f"Trials: {trials}{' (quick: budgets ÷ 40)' if quick else ''}.",
        f"Fig. 8.3: optimal PMP {f3['pmp_cost'][0]:.0f} ± {f3['pmp_cost'][1]:.0f} (paper 1173 ± 596); exact LQG "
        f"optimum (AICO on the extrinsic cost) {f3['lqg_optimum_cost'][0]:.0f} ± {f3['lqg_optimum_cost'][1]:.0f}; "
        f"imitation DMP {f3['imitation_dmp_cost'][0]:.0f} ± {f3['imitation_dmp_cost'][1]:.0f} (paper 1286 ± 556), "
        f"gains {f3['imitation_dmp_gains']}; without the feed-forward ÿ "
        "{:.0f} ± {:.0f}.".format(*f3["imitation_dmp_without_feedforward_cost"]),
        f"Best learned, re-evaluated: PMP {b['pmp'][0]:.0f} ± {b['pmp'][1]:.0f} (paper 1190 ± 584), "
        f"DMP {b['dmp'][0]:.0f} ± {b['dmp'][1]:.0f} (paper 1478 ± 837).",
        f"Table 8.1 (noise): d[1] {b['d1'][0]:.3f} ± {b['d1'][1]:.3f}, g[1] {b['g1'][0]:.3f} ± {b['g1'][1]:.3f}; "
        f"mean log10 r {np.round(b['log_r'], 2).tolist()}, log10 h {np.round(b['log_h'], 2).tolist()}.",
        "",
        "| setting | learner | final cost (mean ± std over trials) | episodes per trial | wall s |",
        "|---|---|---|---|---|",
    ]
    for setting in ("no-noise", "noise"):
        for name in ("PMP-CMA", "DMP-CMA", "DMP-PI2"):
            r = data[f"fig8_4_{setting}"][name]
            lines.append(
                f"| {setting} | {name} | {r['final_mean']:.0f} ± {r['final_std']:.0f} | {r['episodes']:.0f} | "
                f"{r['wall_s']:.1f} |"
            )
    return "\n".join(lines)


def _fig83(var_pmp, var_dmp, phi_pmp, phi_dmp):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.arange(len(var_pmp)) * 0.01
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.5))
    axes[0].plot(t, phi_pmp.T, color="C0", alpha=0.15)
    axes[0].plot(t, phi_dmp.T, color="C1", alpha=0.15)
    axes[0].plot([0.3], [-0.2], "kx", ms=10)
    axes[0].set(xlabel="t (s)", ylabel="φ", title="100 noisy rollouts (blue PMP, orange DMP)")
    axes[1].plot(t, var_pmp, label="PMP")
    axes[1].plot(t, var_dmp, label="DMP")
    axes[1].set(xlabel="t (s)", ylabel="var φ", title="trial-to-trial variance")
    axes[1].legend()
    return fig


def _fig85(phi_pmp, phi_dmp):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.arange(phi_pmp.shape[1]) * 0.01
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.5), sharey=True)
    for ax, phi, title in ((axes[0], phi_dmp, "DMP (new attractor)"), (axes[1], phi_pmp, "PMP (new final state)")):
        ax.plot(t, phi.T)
        ax.plot([0.3], [-0.2], "kx", ms=10)
        ax.set(xlabel="t (s)", title=title)
    axes[0].set_ylabel("φ")
    return fig


register(
    Experiment(
        name=NAME,
        description="PMP (AICO + CMA) vs DMP on the 1-D via-point task: Figs. 8.3–8.5, Table 8.1",
        run=run,
        source="thesis Ch. 8 §8.8 (Figs. 8.3, 8.4, 8.5; Table 8.1)",
    )
)
