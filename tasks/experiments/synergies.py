r"""Reproduction ``synergies``: kinematic synergies for humanoid balance (thesis Ch. 6, §6.2–6.4).

Claim source: thesis Ch. 6 (Figs. 6.5–6.8, 6.10–6.17); spec ``thesis_part2_dmp_synergies.md``
§2.3–2.9, §3, §4 items 2–9. Parts (``mpjax reproduce synergies-<part>``):

* ``figs`` — the synergies themselves: pCoM linear in s with the SP borders at s = ±1
  (±4.75 / ±7.15 cm) and no cross-coupling (Fig. 6.6), largely disjoint joint sets (Fig. 6.7),
  the superposition error over the SP (Fig. 6.8), the postures A–D (Fig. 6.5).
* ``e1`` — the surfboard (random smoothed platform tilts) plus wind W₁, W₂: the open-loop robot
  falls after W₂'s onset (≈ 16 s), the closed loop keeps balance throughout.
* ``e2`` — single support with a kick (waist and right hip pitch/knee): no control falls
  (≈ 7.5 s); DS-KS (the double-support synergies on the stance leg, s₀ = the posture's
  parameters) and SS-KS (synergies built for the stance leg) both balance; x error > z error.
* ``e3a`` — link lengths × 0.5 … 2.5 with the synergies of the unscaled robot on the
  figure-eight task with a weight in the hands, at (K_P, K_D) = (80, 0.1), (50, 0), (20, 0); all
  scalings × gains one batch. ``e3b`` — the (K_P, K_D) log grid on the E2 task with SS-KS.
* ``e4`` — synergy control against the online pseudo-inverse (JPI) on a rounded rectangle:
  the largest size and speed each still balances, and the cost of one control step.

**Choices** (the thesis leaves these open; spec §5 items 7–21), beyond the model's
(:mod:`tasks.hoap2`) and the task's (:mod:`tasks.hoap2_task`):

* The servo lag (0.3 s, :mod:`tasks.hoap2`) is the one constant set against the thesis: the PD
  loop on ṡ from the mCoP is unstable without a lag τ in the loop larger than about
  K_P·k·h/g (the CoP's inverted-pendulum term −(h/g)·CoM̈ turns a fast ṡ into a CoP step the
  wrong way), and the thesis' E3a upper bounds 1.1, 1.45, 2.25 scale as K_P^(−1/2) (1.1·√(80/K_P)
  = 1.1, 1.39, 2.2), the signature of exactly that bound (k and h grow with the link factor).
  0.3 s makes (80, 0.1) balance at factor 1 on level ground; the other E3a bounds are then
  predictions, not fits.
* Gains where the thesis gives none: (K_P, K_D) = (20, 0) for E1, E2 and E4 — (80, 0.1) is the
  figure-eight task's, and in our model it falls at W₁'s onset in E1 (a 5 N step at the torso
  moves the CoP 2–6 cm at once; reported in the summary).
* E1: platform steps of U(±20°) lasting U(1, 4) s through the thesis' filter (the filtered tilt
  stays within about ±5°), 24 s episodes; the winds act on the torso's CoM. E2: the kick is our
  program (the thesis only plots it): the waist bends 1.1 rad over 2–4 s with both arms reaching
  forwards (shoulder pitch −1 rad; our addition: the waist and the kick alone move our robot's
  CoM too little for the unbalanced robot to tip clearly), the free right leg swings back (hip
  pitch +0.1, knee 1.8) over 4–5.5 s and kicks (hip −1.4 over 5.5–6.5 s, knee 0.2 over 6–6.8 s),
  returns over 7.5–9.5 s, the waist straightens over 9–11 s. E3a: the figure-eight
  ỹ = (1.5 sin(2ωt), 3 sin(ωt)) cm·f with a period of 8 s, 0.25 kg in each hand, both shoulders
  pitching 0.5 sin(ωt) rad; success = no fall over two periods; MSE of the mCoP in x. E4: the
  rectangle's half sides are c·(0.6 k_x, 0.6 k_z) with corners rounded at a quarter of the short
  side; size limit: the largest c (period 12 s) and speed limit: the shortest period (c = 0.5)
  that still balance, on a grid.
* Failure ("the mCoP left the SP and the robot fell"): the pelvis tilts > 0.5 rad or the soles
  lose their load (a fall, which ends the episode: :mod:`tasks.hoap2_task`), or the mCoP leaves
  the SP — the measured CoP cannot leave the polygon of the loaded sensors, so "leaves" is the
  moment one edge of the support carries the whole load (the heel or toe sensors, or one side's,
  below 1 % of the weight: the foot rolls on that edge; the SP margin reaches 0). Balanced =
  neither, over the whole episode.

Which claims depend on the stand-in model: every number of E1–E4 (the robot, servos,
disturbances and programs are ours); the synergy properties (figs) hold by construction of the
tables for any tree robot and are model-independent up to the disjointness.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Iterable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from mpjax.host.claims import AtMost, ClaimSpec, Holds, Ordering, Within, evaluate, table
from mpjax.host.report import Report
from mpjax.primitives import synergies as ks
from mpjax.primitives import synergy_control as sc
from tasks import hoap2
from tasks import hoap2_task as ht
from tasks.experiments import Experiment, ExperimentArgs, register

NAME = "synergies"
PARTS = ("figs", "e1", "e2", "e3a", "e3b", "e4")
DT = hoap2.TIMESTEP * hoap2.CONTROL_SKIP
BALANCE_GAINS = (20.0, 0.0)
E1_AMPLITUDE_DEG = 12.0  # the surfboard's step amplitudes U(±12°)
E3A_GAINS = ((80.0, 0.1), (50.0, 0.0), (20.0, 0.0))
KICK = (1.1, -1.4, 0.2)  # E2's waist bend, kick hip pitch and final knee (rad): kick_program
ARM_REACH = -1.0  # rad of shoulder pitch with E2's waist bend
E3A_PAPER = {(80.0, 0.1): (0.85, 1.1), (50.0, 0.0): (0.85, 1.45), (20.0, 0.0): (0.7, 2.25)}


@dataclasses.dataclass(frozen=True)
class Mode:
    name: str
    quick: bool
    e1_seeds: int
    e1_seconds: float
    e2_seconds: float
    e3a_factors: tuple[float, ...]
    e3a_seconds: float
    e3b_grid: int
    e4_sizes: tuple[float, ...]
    e4_periods: tuple[float, ...]
    superposition_grid: int


QUICK = Mode(
    name="quick",
    quick=True,
    e1_seeds=2,
    e1_seconds=24.0,
    e2_seconds=12.0,
    e3a_factors=tuple(np.round(np.arange(0.5, 2.51, 0.25), 3)),
    e3a_seconds=16.0,
    e3b_grid=5,
    e4_sizes=(0.4, 0.7, 1.0, 1.3),
    e4_periods=(12.0, 6.0, 3.0, 1.5),
    superposition_grid=9,
)
FULL = Mode(
    name="full",
    quick=False,
    e1_seeds=8,
    e1_seconds=24.0,
    e2_seconds=12.0,
    e3a_factors=tuple(np.round(np.arange(0.5, 2.501, 0.05), 3)),
    e3a_seconds=16.0,
    e3b_grid=11,
    e4_sizes=tuple(np.round(np.arange(0.3, 1.61, 0.05), 3)),
    e4_periods=tuple(np.round(12.0 / np.arange(1, 13), 3)),
    superposition_grid=41,
)


def _steps(seconds: float) -> int:
    return round(seconds / DT)


def _time(n: int) -> np.ndarray:
    return np.arange(n) * DT


def _minimum_jerk(t: np.ndarray, t0: float, t1: float) -> np.ndarray:
    u = np.clip((t - t0) / (t1 - t0), 0.0, 1.0)
    return u**3 * (10 - 15 * u + 6 * u**2)


# ---------------------------------------------------------------------------------------------
# figs


def run_figs(robot: ht.Robot, mode: Mode, engine: str) -> tuple[dict, dict, dict]:
    syn, model, r = robot.synergies, robot.model, robot.config.robot
    out = jax.jit(ks.table_outputs, static_argnums=1)(model, r, syn)
    s = ks.grid(syn.entries)
    pc = np.asarray(out["pcom"])  # (2, 2J+1, 2)
    k = np.asarray(hoap2.SP_HALF)
    lin = [float(np.max(np.abs(pc[a, :, a] - k[a] * s))) for a in (0, 1)]
    cross = [float(np.max(np.abs(pc[a, :, 1 - a]))) for a in (0, 1)]
    # Fig. 6.7: how much the two synergies share joints: cosine of their |Δq| profiles over s.
    use = np.abs(np.asarray(syn.table))[:, :, list(hoap2.layout(robot.mj_model).legs)].sum(axis=1)  # (2, 12)
    overlap = float(use[0] @ use[1] / (np.linalg.norm(use[0]) * np.linalg.norm(use[1])))
    # Fig. 6.8: superposition error on a grid over the SP.
    g = np.linspace(-1, 1, mode.superposition_grid)
    sx, sz = np.meshgrid(g, g, indexing="ij")
    err_fn = jax.jit(jax.vmap(lambda a, b: ks.superposition_error(model, r, syn, a, b)))
    err = np.asarray(err_fn(jnp.asarray(sx.ravel(), jnp.float32), jnp.asarray(sz.ravel(), jnp.float32))).reshape(
        sx.shape
    )
    corner = np.maximum(np.abs(sx), np.abs(sz)) > 0.75
    inner = np.maximum(np.abs(sx), np.abs(sz)) <= 0.5
    results = {
        "linearity_mm": {"x": 1e3 * lin[0], "z": 1e3 * lin[1]},
        "border_cm": {
            "x": 100 * float(pc[0, -1, 0]),
            "-x": 100 * float(pc[0, 0, 0]),
            "z": 100 * float(pc[1, -1, 1]),
            "-z": 100 * float(pc[1, 0, 1]),
        },
        "cross_mm": max(cross) * 1e3,
        "torso_deg": float(np.degrees(np.max(np.asarray(out["torso"])))),
        "foot_mm": 1e3 * float(np.max(np.asarray(out["foot_pos"]))),
        "foot_deg": float(np.degrees(np.max(np.asarray(out["foot_rot"])))),
        "residual": float(np.max(np.asarray(syn.residual))),
        "overlap": overlap,
        "superposition_mm": {
            "inner_median": 1e3 * float(np.median(err[inner])),
            "outer_max": 1e3 * float(err[corner].max()),
            "inner_max": 1e3 * float(err[inner].max()),
        },
        "s_single": robot.s_single.tolist(),
    }
    figures = {
        "synergy_outputs": _fig_outputs(s, pc, k),
        "synergy_joints": _fig_joints(s, syn),
        "superposition": _fig_superposition(g, err),
        "postures": _fig_postures(robot),
    }
    data = {"table": ks.as_dict(syn), "superposition_mm": (1e3 * err).tolist(), "build_s": robot.build_seconds}
    return results, figures, data


CLAIMS_FIGS = table(
    ClaimSpec(
        "fig6.6-linear-x", "pCoM_x − k_x s_x over s_x ∈ [−1, 1], max (mm)", 0.0, Within(abs=1.0), ("linearity_mm", "x")
    ),
    ClaimSpec(
        "fig6.6-linear-z", "pCoM_z − k_z s_z over s_z ∈ [−1, 1], max (mm)", 0.0, Within(abs=1.0), ("linearity_mm", "z")
    ),
    ClaimSpec(
        "fig6.6-border-x", "pCoM_x at s_x = 1 (cm): the SP's front border", 4.75, Within(rel=0.02), ("border_cm", "x")
    ),
    ClaimSpec(
        "fig6.6-border-z", "pCoM_z at s_z = 1 (cm): the SP's side border", 7.15, Within(rel=0.02), ("border_cm", "z")
    ),
    ClaimSpec(
        "fig6.6-cross",
        "cross-coupling: |pCoM_z| along Φ_x and |pCoM_x| along Φ_z, max (mm)",
        0.0,
        Within(abs=1.0),
        "cross_mm",
    ),
    ClaimSpec("ks-upright", "torso rotation over both tables, max (deg)", 0.0, Within(abs=0.5), "torso_deg"),
    ClaimSpec(
        "ks-feet", "right foot moved relative to the left over both tables, max (mm)", 0.0, Within(abs=1.0), "foot_mm"
    ),
    ClaimSpec(
        "fig6.7-disjoint",
        "joint overlap of Φ_x and Φ_z (cosine of their |Δq| profiles)",
        "largely disjoint",
        Holds(AtMost(0.3)),
        "overlap",
        shown="{overlap:.2f}",
    ),
    ClaimSpec(
        "fig6.8-superposition",
        "superposition error inside |s| ≤ 0.5, median (mm)",
        "quite small",
        Holds(AtMost(2.0)),
        ("superposition_mm", "inner_median"),
        shown="{superposition_mm[inner_median]:.2f} mm",
    ),
    ClaimSpec(
        "fig6.8-corners",
        "superposition error largest near the SP corners (outer max > inner max)",
        "except at the corners",
        Holds(lambda r: r["outer_max"] > r["inner_max"]),
        "superposition_mm",
        shown="outer max {superposition_mm[outer_max]:.2f} mm vs inner max {superposition_mm[inner_max]:.2f} mm",
    ),
)


# ---------------------------------------------------------------------------------------------
# Episodes


def _margin_exit(obs: np.ndarray, length: np.ndarray, threshold: float = 1e-4) -> np.ndarray:
    """(B,) the first time (s) the mCoP left the SP (margin below ``threshold``: one edge of the
    support carries the whole load, the foot rolls on it), inf if never."""
    out = np.full(obs.shape[0], np.inf)
    for b in range(obs.shape[0]):
        hit = np.flatnonzero(obs[b, : max(int(length[b]), 1), 5] < threshold)
        if hit.size:
            out[b] = hit[0] * DT
    return out


def _balanced(out: dict) -> np.ndarray:
    """(B,) bool: the episode neither fell nor had its mCoP leave the SP."""
    return ~out["fell"] & ~np.isfinite(_margin_exit(out["observations"], out["length"]))


def _program(q: np.ndarray, n: int) -> np.ndarray:
    return np.broadcast_to(np.asarray(q, np.float64), (n, len(hoap2.JOINTS))).copy()


def run_e1(robot: ht.Robot, mode: Mode, engine: str, seed: int) -> tuple[dict, dict, dict]:
    n = _steps(mode.e1_seconds)
    seeds = mode.e1_seeds
    tilts = np.stack(
        [
            ht.surfboard(jax.random.PRNGKey(1000 * seed + i), n, amplitude=np.radians(E1_AMPLITUDE_DEG))
            for i in range(seeds)
        ]
    )
    arms = [("open", (0.0, 0.0), 0.0), ("closed", BALANCE_GAINS, 1.0), ("closed-80", (80.0, 0.1), 1.0)]
    b = seeds * len(arms)
    gains = np.repeat([a[1] for a in arms], seeds, axis=0)
    enabled = np.repeat([a[2] for a in arms], seeds)
    params = ht.batch_params(
        b,
        robot.synergies,
        gains=gains,
        reference=np.zeros((n, 2)),
        program=_program(robot.q_init, n),
        mask=robot.leg_mask,
        s0=np.zeros(2),
        enabled=enabled,
        half_extent=hoap2.SP_HALF,
    )
    platform = np.tile(tilts, (len(arms), 1, 1))
    wind = np.broadcast_to(ht.winds(n), (b, n, 3))
    out = ht.run_episodes(
        engine,
        robot.mj_model,
        sc.SynergyBalance(),
        params,
        np.broadcast_to(robot.q_init, (b, 25)),
        np.broadcast_to(robot.origin, (b, 3)),
        platform,
        wind,
    )
    fall_t = np.where(out["fell"], out["length"] * DT, np.inf)
    exits = _margin_exit(out["observations"], out["length"])
    failed = np.minimum(fall_t, exits)
    per = {name: slice(i * seeds, (i + 1) * seeds) for i, (name, _, _) in enumerate(arms)}
    open_fail = failed[per["open"]]
    hit = np.isfinite(open_fail)
    results = {
        "open_fail_median_s": float(np.median(open_fail[hit])) if hit.any() else np.inf,
        "open_failures_after_w2": bool(hit.any() and np.all(open_fail[hit] >= 15.0)),
        "fail_fraction": {
            "open loop": float(np.mean(hit)),
            "closed loop": float(np.mean(np.isfinite(failed[per["closed"]]))),
        },
        "first_failure_s": float(np.min(failed[: 2 * seeds])),
        "closed_fell": float(np.mean(out["fell"][per["closed"]])),
        "closed_exit": float(np.mean(np.isfinite(exits[per["closed"]]))),
        "closed80_fell": float(np.mean(out["fell"][per["closed-80"]])),
        "closed80_fall_s": float(np.median(fall_t[per["closed-80"]])),
    }
    data = {
        "fall_s": {k: fall_t[v].tolist() for k, v in per.items()},
        "exit_s": {k: exits[v].tolist() for k, v in per.items()},
    }
    figures = {"e1_surfboard": _fig_e1(out, tilts, per, n)}
    return results, figures, data


CLAIMS_E1 = table(
    ClaimSpec(
        "e1-open-fails",
        "open loop: time the mCoP leaves the SP (or the robot falls), median over the seeds where it does (s)",
        16.0,
        Within(abs=1.5),
        "open_fail_median_s",
    ),
    ClaimSpec(
        "e1-open-after-w2",
        "open loop: it fails in some seeds, every time after W₂'s onset (15 s)",
        "after W₂",
        Holds(bool),
        "open_failures_after_w2",
    ),
    ClaimSpec(
        "e1-closed-balances",
        "closed loop (K_P, K_D) = (20, 0): fraction of seeds that fell",
        0.0,
        Within(abs=0.0),
        "closed_fell",
    ),
    ClaimSpec(
        "e1-closed-inside", "closed loop: fraction of seeds whose mCoP left the SP", 0.0, Within(abs=0.0), "closed_exit"
    ),
    ClaimSpec(
        "e1-closed-vs-open",
        "the closed loop fails in fewer seeds than the open loop (fractions of seeds)",
        "closed < open",
        Ordering(("open loop", "closed loop"), ">"),
        "fail_fraction",
    ),
)


def kick_program(
    q_single: np.ndarray, n: int, waist: float = KICK[0], hip: float = KICK[1], knee: float = KICK[2]
) -> np.ndarray:
    """(T, 25) E2's joint program: q_single with the waist bend and the right leg's kick (module
    docstring): ``waist`` (rad) over 2–4 s, back over 9–11 s, both arms reaching forwards with it
    (shoulder pitch :data:`ARM_REACH`); the right hip pitches back to +0.1
    with the knee flexed to 1.8 over 4–5.5 s, then kicks forwards to ``hip`` over 5.5–6.5 s while
    the knee extends to ``knee`` over 6–6.8 s (late, so the foot clears the platform), and both
    return to the lifted posture over 7.5–9.5 s."""
    t = _time(n)
    prog = _program(q_single, n)
    body, h, k = hoap2.joint_index(("body_joint_1", "rleg_joint_3", "rleg_joint_4"))
    h0, k0 = q_single[h], q_single[k]
    bend = _minimum_jerk(t, 2, 4) - _minimum_jerk(t, 9, 11)
    prog[:, body] = waist * bend
    for arm in hoap2.joint_index(("larm_joint_1", "rarm_joint_1")):  # both arms reach forwards with the bend
        prog[:, arm] = q_single[arm] + ARM_REACH * bend
    back, swing, extend, ret = (
        _minimum_jerk(t, 4, 5.5),
        _minimum_jerk(t, 5.5, 6.5),
        _minimum_jerk(t, 6.0, 6.8),
        _minimum_jerk(t, 7.5, 9.5),
    )
    prog[:, h] = h0 + (0.1 - h0) * back + (hip - 0.1) * swing + (h0 - hip) * ret
    prog[:, k] = k0 + (1.8 - k0) * back + (knee - 1.8) * extend + (k0 - knee) * ret
    return prog


def _e2_batch(robot: ht.Robot, n: int, gains: np.ndarray, strategy: list[str], kick: tuple = KICK):
    """Params of E2 episodes: each row's gains and strategy ("none", "ds", "ss")."""
    b = len(strategy)
    prog = kick_program(robot.q_single, n, *kick)
    left = robot.left_mask
    left_idx = np.flatnonzero(left)
    ds_prog = prog.copy()
    ds_prog[:, left_idx] = robot.q_init[left_idx]  # DS-KS: q_init's left leg + Δq(s), s₀ = the posture's
    programs = np.stack([ds_prog if s in ("ds", "none") else prog for s in strategy])
    s0 = np.stack([robot.s_single if s in ("ds", "none") else np.zeros(2) for s in strategy])
    enabled = np.asarray([0.0 if s == "none" else 1.0 for s in strategy])
    half = np.stack([hoap2.SP_HALF if s != "ss" else (hoap2.FOOT_LENGTH / 2, hoap2.FOOT_WIDTH / 2) for s in strategy])
    tables = [robot.synergies if s != "ss" else robot.synergies_single for s in strategy]
    syn = jax.tree.map(lambda *x: jnp.stack(x), *tables)
    ref = np.broadcast_to(-robot.origin[:2], (n, 2))  # the left sole's centre in the platform frame
    base = ht.batch_params(
        b,
        robot.synergies,
        gains=gains,
        reference=ref,
        program=programs,
        mask=left,
        s0=s0,
        enabled=enabled,
        half_extent=half,
    )
    return dataclasses.replace(base, synergies=syn), ref


def run_e2(robot: ht.Robot, mode: Mode, engine: str) -> tuple[dict, dict, dict]:
    n = _steps(mode.e2_seconds)
    strategy = ["none", "ds", "ss"]
    params, ref = _e2_batch(robot, n, np.broadcast_to(BALANCE_GAINS, (3, 2)), strategy)
    platform, wind = ht.still(n)
    out = ht.run_episodes(
        engine,
        robot.mj_model,
        sc.SynergyBalance(),
        params,
        np.broadcast_to(robot.q_single, (3, 25)),
        np.broadcast_to(robot.origin, (3, 3)),
        np.broadcast_to(platform, (3, n, 2)),
        np.broadcast_to(wind, (3, n, 3)),
    )
    err = ref[None] - out["observations"][:, :, :2]
    rms = {s: np.sqrt(np.mean(err[i, : out["length"][i]] ** 2, axis=0)) for i, s in enumerate(strategy)}
    failed = np.minimum(
        np.where(out["fell"], out["length"] * DT, np.inf), _margin_exit(out["observations"], out["length"])
    )
    results = {
        "none_fall_s": float(failed[0]),
        "ds_balanced": float(not np.isfinite(failed[1])),
        "ss_balanced": float(not np.isfinite(failed[2])),
        "rms_mm": {
            "DS-KS x": 1e3 * float(rms["ds"][0]),
            "DS-KS z": 1e3 * float(rms["ds"][1]),
            "SS-KS x": 1e3 * float(rms["ss"][0]),
            "SS-KS z": 1e3 * float(rms["ss"][1]),
        },
        "s_single": robot.s_single.tolist(),
    }
    figures = {"e2_kick": _fig_e2(out, err, strategy, n)}
    return results, figures, {"length": out["length"].tolist(), "rms_mm": results["rms_mm"]}


CLAIMS_E2 = table(
    ClaimSpec(
        "e2-none-falls",
        "no balance control: time it tips over (the mCoP leaves the SP, or it falls) (s)",
        7.5,
        Within(abs=1.0),
        "none_fall_s",
    ),
    ClaimSpec(
        "e2-ds-balances",
        "DS-KS (s₀ from the single-support posture) keeps balance (mCoP inside the SP)",
        1.0,
        Within(abs=0.0),
        "ds_balanced",
    ),
    ClaimSpec("e2-ss-balances", "SS-KS keeps balance (mCoP inside the SP)", 1.0, Within(abs=0.0), "ss_balanced"),
    ClaimSpec(
        "e2-x-over-z",
        "RMS mCoP error: x larger than z (both strategies)",
        "x > z",
        Ordering((("DS-KS x", "SS-KS x"), ("DS-KS z", "SS-KS z")), ">"),
        "rms_mm",
    ),
)


# ---------------------------------------------------------------------------------------------
# E3


def figure_eight(n: int, factor: float = 1.0, period: float = 8.0) -> np.ndarray:
    """(T, 2) E3a's reference (m): (1.5 sin 2ωt, 3 sin ωt) cm × the link factor."""
    w = 2 * np.pi / period
    t = _time(n)
    return factor * np.stack([0.015 * np.sin(2 * w * t), 0.03 * np.sin(w * t)], axis=1)


def weight_program(q_init: np.ndarray, n: int, period: float = 8.0) -> np.ndarray:
    """(T, 25) both shoulders pitching 0.5 sin ωt rad (the arms manipulating the weight)."""
    prog = _program(q_init, n)
    w = 2 * np.pi / period
    for j in hoap2.joint_index(("larm_joint_1", "rarm_joint_1")):
        prog[:, j] = q_init[j] - 0.5 * np.sin(w * _time(n))
    return prog


def run_e3a(robot: ht.Robot, mode: Mode, engine: str) -> tuple[dict, dict, dict]:
    n = _steps(mode.e3a_seconds)
    loaded = hoap2.load(load=0.25)
    factors = np.asarray(mode.e3a_factors)
    rows = [(g, f) for g in E3A_GAINS for f in factors]
    b = len(rows)
    models = [hoap2.scaled_model(loaded, float(f)) for _, f in rows]
    refs = np.stack([figure_eight(n, f) for _, f in rows])
    params = ht.batch_params(
        b,
        robot.synergies,
        gains=np.asarray([g for g, _ in rows]),
        reference=refs,
        program=weight_program(robot.q_init, n),
        mask=robot.leg_mask,
        s0=np.zeros(2),
        enabled=1.0,
        half_extent=np.asarray(hoap2.SP_HALF) * np.asarray([f for _, f in rows])[:, None],
    )
    platform, wind = ht.still(n)
    out = ht.run_episodes(
        engine,
        models,
        sc.SynergyBalance(),
        params,
        np.broadcast_to(robot.q_init, (b, 25)),
        robot.origin[None] * factors[np.arange(b) % len(factors)][:, None],
        np.broadcast_to(platform, (b, n, 2)),
        np.broadcast_to(wind, (b, n, 3)),
    )
    ok = _balanced(out)
    mse = np.mean((refs[:, :, 0] - out["observations"][:, :, 0]) ** 2, axis=1)
    ranges, widths, mse1 = {}, {}, {}
    for gi, g in enumerate(E3A_GAINS):
        sel = ok[gi * len(factors) : (gi + 1) * len(factors)]
        label = f"({g[0]:g}, {g[1]:g})"
        lo, hi = _balanced_range(factors, sel)
        ranges[label] = (lo, hi)
        widths[label] = hi - lo if np.isfinite(lo) else 0.0
        i1 = gi * len(factors) + int(np.argmin(np.abs(factors - 1.0)))
        mse1[label] = float(mse[i1] * 1e6) if ok[i1] else float("inf")
    results = {"ranges": ranges, "widths": widths, "mse_at_1_mm2": mse1}
    for label, (lo, hi) in ranges.items():
        results[f"lo {label}"], results[f"hi {label}"] = lo, hi
    figures = {"e3a_scaling": _fig_e3a(factors, ok, mse, out, refs, len(factors))}
    return results, figures, {"ok": ok.tolist(), "mse_m2": mse.tolist(), "factors": factors.tolist()}


def _balanced_range(factors: np.ndarray, ok: np.ndarray) -> tuple[float, float]:
    """The contiguous balanced range of factors around 1 (nan, nan if 1 itself fails)."""
    i = int(np.argmin(np.abs(factors - 1.0)))
    if not ok[i]:
        return float("nan"), float("nan")
    lo = hi = i
    while lo > 0 and ok[lo - 1]:
        lo -= 1
    while hi < len(factors) - 1 and ok[hi + 1]:
        hi += 1
    return float(factors[lo]), float(factors[hi])


CLAIMS_E3A = table(
    *(
        ClaimSpec(
            f"e3a-{side}-{g[0]:g}-{g[1]:g}",
            f"link factors balanced at (K_P, K_D) = ({g[0]:g}, {g[1]:g}): {side} end",
            E3A_PAPER[g][0 if side == "lo" else 1],
            Within(rel=0.0, abs=0.1 if side == "lo" else 0.15 * E3A_PAPER[g][1]),
            f"{side} ({g[0]:g}, {g[1]:g})",
        )
        for g in E3A_GAINS
        for side in ("lo", "hi")
    ),
    ClaimSpec(
        "e3a-robustness",
        "slower controllers are more robust: balanced range widths",
        "20 > 50 > 80",
        Ordering(("(20, 0)", "(50, 0)", "(80, 0.1)"), ">="),
        "widths",
    ),
    ClaimSpec(
        "e3a-tracking",
        "…but track worse: x MSE at factor 1 (mm²)",
        "20 worst",
        Ordering(("(20, 0)", ("(50, 0)", "(80, 0.1)")), ">"),
        "mse_at_1_mm2",
    ),
)


def run_e3b(robot: ht.Robot, mode: Mode, engine: str) -> tuple[dict, dict, dict]:
    n = _steps(mode.e2_seconds)
    kp = np.logspace(-2, 2, mode.e3b_grid)  # the axes of Fig. 6.16: 10⁻² … 10²
    kd = np.logspace(-2, 2, mode.e3b_grid)
    grid = np.asarray([(p, d) for p in kp for d in kd])
    b = len(grid)
    params, _ = _e2_batch(robot, n, grid, ["ss"] * b)
    platform, wind = ht.still(n)
    out = ht.run_episodes(
        engine,
        robot.mj_model,
        sc.SynergyBalance(),
        params,
        np.broadcast_to(robot.q_single, (b, 25)),
        np.broadcast_to(robot.origin, (b, 3)),
        np.broadcast_to(platform, (b, n, 2)),
        np.broadcast_to(wind, (b, n, 3)),
    )
    ok = _balanced(out).reshape(len(kp), len(kd))
    results = {
        "decades_kp": _decades(kp, ok.any(axis=1)),
        "decades_kd": _decades(kd, ok.any(axis=0)),
        "balanced": float(ok.mean()),
    }
    return results, {"e3b_gains": _fig_e3b(kp, kd, ok)}, {"kp": kp.tolist(), "kd": kd.tolist(), "ok": ok.tolist()}


def _decades(values: np.ndarray, ok: np.ndarray) -> float:
    """log₁₀ span of the balanced values (0 if none or one)."""
    if ok.sum() < 2:
        return 0.0
    v = values[ok]
    return float(np.log10(v.max() / v.min()))


CLAIMS_E3B = table(
    ClaimSpec("e3b-kp-decades", "balancing K_P values span (decades, any K_D)", 2.0, Within(abs=0.7), "decades_kp"),
    ClaimSpec("e3b-kd-decades", "balancing K_D values span (decades, any K_P)", 2.0, Within(abs=0.7), "decades_kd"),
)


# ---------------------------------------------------------------------------------------------
# E4


def rounded_rectangle(n: int, size: float, period: float, corner: float = 0.25) -> np.ndarray:
    """(T, 2) the rounded rectangle with half sides size·(0.6 k_x, 0.6 k_z), corner radius
    ``corner`` × the short half side, traversed at constant speed once per ``period`` (starting
    at the centre of the front side after a 1 s ramp from the SP centre)."""
    a, c = size * 0.6 * hoap2.SP_HALF[0], size * 0.6 * hoap2.SP_HALF[1]
    r = corner * min(a, c)
    pts = []
    for theta in np.linspace(0, 2 * np.pi, 721)[:-1]:
        d = np.array([np.cos(theta), np.sin(theta)])
        # a superellipse-like rounded box via the support point of a box shrunk by r plus a circle
        box = np.array([a - r, c - r])
        scale = np.min(np.where(np.abs(d) > 1e-12, box / np.maximum(np.abs(d), 1e-12), np.inf))
        pts.append(np.clip(d * scale, -box, box) + r * d)
    pts = np.asarray(pts)
    seg = np.linalg.norm(np.diff(np.vstack([pts, pts[:1]]), axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    t = _time(n)
    phase = (t / period) % 1.0 * arc[-1]
    x = np.interp(phase, arc, np.vstack([pts, pts[:1]])[:, 0])
    z = np.interp(phase, arc, np.vstack([pts, pts[:1]])[:, 1])
    ramp = _minimum_jerk(t, 0.0, 1.0)
    return np.stack([x, z], axis=1) * ramp[:, None]


def _limit(values: np.ndarray, ok: np.ndarray, larger_is_harder: bool) -> float:
    """The hardest value that still balanced, walking from the easiest until the first failure."""
    order = np.argsort(values) if larger_is_harder else np.argsort(-values)
    best = float("nan")
    for i in order:
        if not ok[i]:
            break
        best = float(values[i])
    return best


def run_e4(robot: ht.Robot, mode: Mode, engine: str) -> tuple[dict, dict, dict]:
    n_period = max(mode.e4_periods)
    sizes, periods = np.asarray(mode.e4_sizes), np.asarray(mode.e4_periods)
    cases = [("size", c, 12.0) for c in sizes] + [("speed", 0.5, p) for p in periods]
    n = _steps(1.0 + 2 * n_period)
    refs = np.stack([rounded_rectangle(n, c, p) for _, c, p in cases])
    b = len(cases)
    params = ht.batch_params(
        b,
        robot.synergies,
        gains=BALANCE_GAINS,
        reference=refs,
        program=_program(robot.q_init, n),
        mask=robot.leg_mask,
        s0=np.zeros(2),
        enabled=1.0,
        half_extent=hoap2.SP_HALF,
    )
    platform, wind = ht.still(n)
    args = (
        np.broadcast_to(robot.q_init, (b, 25)),
        np.broadcast_to(robot.origin, (b, 3)),
        np.broadcast_to(platform, (b, n, 2)),
        np.broadcast_to(wind, (b, n, 3)),
    )
    res, limits = {}, {}
    for name, policy, p, batched in (
        ("synergies", sc.SynergyBalance(), params, True),
        (
            "online JPI",
            sc.OnlineJPI(robot.config),
            sc.JPIParams(balance=params, model=robot.model),
            sc.JPIParams(balance=True, model=False),
        ),
    ):
        out = ht.run_episodes(engine, robot.mj_model, policy, p, *args, params_batched=batched)
        ok = _balanced(out)
        k = len(sizes)
        limits[name] = {"size": _limit(sizes, ok[:k], True), "period_s": _limit(periods, ok[k:], False)}
        res[name] = out
    cost = control_step_cost(robot)
    size_diff = abs(limits["synergies"]["size"] / limits["online JPI"]["size"] - 1)
    speed_diff = abs(limits["synergies"]["period_s"] / limits["online JPI"]["period_s"] - 1)
    results = {
        "size_diff_pct": 100 * size_diff,
        "speed_diff_pct": 100 * speed_diff,
        "limits": limits,
        "cost_ratio": cost["ratio"],
        "cost_us": cost,
    }
    return results, {"e4_tracking": _fig_e4(res, refs, cases)}, {"limits": limits, "cost": cost}


def control_step_cost(robot: ht.Robot, repeats: int = 300, batch: int = 256) -> dict[str, Any]:
    """Wall time of one jitted control step (``act``) of the synergy controller and of the online
    JPI, on the default device, in this process: ``synergies`` / ``online JPI`` the median (µs) for
    one episode (host dispatch included: what a robot's control loop pays; ``times_s`` every
    call's), ``batched`` the median per episode (µs) of one call for ``batch`` episodes (vmapped:
    the compute itself), ``flops`` XLA's count per episode step; ``ratio`` / ``ratio_batched`` /
    ``ratio_flops`` JPI over synergies."""
    n = 10
    base = sc.BalanceParams(
        synergies=robot.synergies,
        gains=jnp.asarray(BALANCE_GAINS, jnp.float32),
        reference=jnp.zeros((n, 2)),
        program=jnp.asarray(_program(robot.q_init, n), jnp.float32),
        mask=jnp.asarray(robot.leg_mask, jnp.float32),
        s0=jnp.zeros(2),
        enabled=jnp.asarray(1.0),
        half_extent=jnp.asarray(hoap2.SP_HALF, jnp.float32),
    )
    obs = jnp.zeros((ht.OBS_DIM,), jnp.float32).at[0].set(0.003)
    out: dict[str, Any] = {"times_s": {}, "batched": {}, "flops": {}, "batch": batch}
    t = jnp.asarray(3, jnp.int32)
    key = jax.random.PRNGKey(1)
    for name, policy, p in (
        ("synergies", sc.SynergyBalance(), base),
        ("online JPI", sc.OnlineJPI(robot.config), sc.JPIParams(balance=base, model=robot.model)),
    ):
        state = policy.init(jax.random.PRNGKey(0), p, obs)
        act = jax.jit(policy.act)
        jax.block_until_ready(act(p, state, obs, t, key))
        times = []
        for _ in range(repeats):
            start = time.perf_counter()
            jax.block_until_ready(act(p, state, obs, t, key))
            times.append(time.perf_counter() - start)
        out[name] = 1e6 * float(np.median(times))
        out["times_s"][name] = times
        many = jax.jit(jax.vmap(policy.act, in_axes=(None, None, 0, None, None)))
        obs_b = jnp.broadcast_to(obs, (batch, obs.shape[0]))
        compiled = many.lower(p, state, obs_b, t, key).compile()
        cost = compiled.cost_analysis()
        cost = cost[0] if isinstance(cost, list) else cost
        out["flops"][name] = float(cost.get("flops", float("nan"))) / batch if cost else float("nan")
        jax.block_until_ready(compiled(p, state, obs_b, t, key))
        runs = []
        for _ in range(max(5, repeats // 30)):
            start = time.perf_counter()
            jax.block_until_ready(compiled(p, state, obs_b, t, key))
            runs.append(time.perf_counter() - start)
        out["batched"][name] = 1e6 * float(np.median(runs)) / batch
    out["ratio"] = out["online JPI"] / out["synergies"]
    out["ratio_batched"] = out["batched"]["online JPI"] / out["batched"]["synergies"]
    out["ratio_flops"] = out["flops"]["online JPI"] / out["flops"]["synergies"]
    return out


CLAIMS_E4 = table(
    ClaimSpec(
        "e4-size",
        "largest balanced rectangle: synergies vs online JPI, difference (%)",
        1.0,
        Holds(AtMost(5.0)),
        "size_diff_pct",
        shown="{size_diff_pct:.1f} % (synergies {limits[synergies][size]}, JPI {limits[online JPI][size]})",
    ),
    ClaimSpec(
        "e4-speed",
        "fastest balanced rectangle: difference (%)",
        1.0,
        Holds(AtMost(5.0)),
        "speed_diff_pct",
        shown="{speed_diff_pct:.1f} % (period synergies {limits[synergies][period_s]} s, "
        "JPI {limits[online JPI][period_s]} s)",
    ),
    ClaimSpec(
        "e4-cost",
        "online JPI / synergy lookup, time per control step (×)",
        80.0,
        Within(rel=0.5),
        "cost_ratio",
        shown="{cost_ratio:.0f}× one episode ({cost_us[synergies]:.1f} µs vs {cost_us[online JPI]:.1f} µs, dispatch "
        "included); {cost_us[ratio_batched]:.0f}× per episode in a batch of {cost_us[batch]}; "
        "{cost_us[ratio_flops]:.0f}× in flops",
    ),
)


# ---------------------------------------------------------------------------------------------
# Figures (matplotlib, Agg)


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _fig_outputs(s, pc, k):
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4))
    for a, ax in enumerate(axes):
        ax.plot(s, 100 * pc[a, :, 0], label="pCoM_x")
        ax.plot(s, 100 * pc[a, :, 1], label="pCoM_z")
        ax.plot(s, 100 * k[a] * s, "k:", lw=0.8, label="k·s")
        ax.axvline(-1, color="r", ls="--", lw=0.6)
        ax.axvline(1, color="r", ls="--", lw=0.6)
        ax.set_xlabel(f"s_{'xz'[a]}")
        ax.set_ylabel("cm")
        ax.set_title(f"Φ_{'xz'[a]} (Fig. 6.6)", fontsize=9)
        ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def _fig_joints(s, syn):
    plt = _plt()
    legs = list(hoap2.joint_index(hoap2.LEGS))
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), sharey=True)
    vmax = float(np.abs(np.asarray(syn.table)[:, :, legs]).max())
    for a, ax in enumerate(axes):
        im = ax.imshow(
            np.asarray(syn.table)[a][:, legs].T,
            aspect="auto",
            cmap="RdBu_r",
            vmin=-vmax,
            vmax=vmax,
            extent=(s[0], s[-1], len(legs) - 0.5, -0.5),
        )
        ax.set_yticks(
            range(len(legs)),
            [f"{n} ({r[1]})" for n, r in zip(hoap2.LEGS, hoap2.LEG_CHAIN * 2, strict=True)],
            fontsize=6,
        )
        ax.set_xlabel(f"s_{'xz'[a]}")
        ax.set_title(f"Δq of Φ_{'xz'[a]} (rad, Fig. 6.7)", fontsize=9)
    fig.colorbar(im, ax=axes, shrink=0.8)
    return fig


def _fig_superposition(g, err):
    plt = _plt()
    fig, ax = plt.subplots(figsize=(4.6, 3.8))
    kx, kz = hoap2.SP_HALF
    im = ax.imshow(
        1e3 * err.T, origin="lower", extent=(-100 * kx, 100 * kx, -100 * kz, 100 * kz), aspect="equal", cmap="viridis"
    )
    fig.colorbar(im, ax=ax, label="superposition error (mm)")
    for y0 in (-1, 1):  # the feet's outlines
        yc = y0 * hoap2.HIP_ANCHOR[1]
        ax.add_patch(
            plt.Rectangle(
                (-100 * kx, 100 * (yc - hoap2.FOOT_WIDTH / 2)),
                200 * kx,
                100 * hoap2.FOOT_WIDTH,
                fill=False,
                ls=":",
                color="w",
            )
        )
    ax.set_xlabel("pCoM_x (cm)")
    ax.set_ylabel("pCoM_z (cm)")
    ax.set_title("Fig. 6.8: ‖f(q_init + Δq_x + Δq_z) − ideal‖", fontsize=8)
    return fig


def _fig_postures(robot: ht.Robot):
    plt = _plt()
    syn, r = robot.synergies, robot.config.robot
    # the thesis' [s_x/s_z]; its s_z is minus ours (tasks.hoap2: its lateral axis points right)
    cases = {"A [0/0]": (0.0, 0.0), "B [0.8/0]": (0.8, 0.0), "C [0/−0.8]": (0.0, 0.8), "D [−0.5/0.5]": (-0.5, -0.5)}
    fig, axes = plt.subplots(2, 4, figsize=(11, 5.4))
    local = {b: i for i, b in enumerate(r.bodies)}
    links = [(local[p], i) for i, p in enumerate(r.parents) if p >= 0]
    for col, (label, (sx, sz)) in enumerate(cases.items()):
        q = ks.posture(syn, sx, sz)
        pos, _ = ks.body_frames(robot.model, r, q)
        f = ks.frames(robot.model, r, q)
        rel = np.asarray((pos - f["left_pos"]) @ f["left_rot"]) - np.asarray(syn.origin)  # SP frame
        com = np.asarray(f["com"] - syn.origin)
        for row, (i, j, name) in enumerate(((0, 2, "side (x–up)"), (1, 2, "front (z–up)"))):
            ax = axes[row, col]
            for p, b in links:
                ax.plot([rel[p, i], rel[b, i]], [rel[p, j], rel[b, j]], "-", color="0.3", lw=1.5)
            ax.plot(com[i], com[j], "o", color="C3", ms=5)
            ax.plot([com[i], com[i]], [com[j], 0], ":", color="C3", lw=0.8)
            half = hoap2.SP_HALF[i]
            ax.axvspan(-half, half, ymax=0.03, color="0.7")
            ax.axvline(-half, color="r", ls="--", lw=0.5)
            ax.axvline(half, color="r", ls="--", lw=0.5)
            ax.set_aspect("equal")
            ax.set_xlim(-0.15, 0.15)
            ax.set_ylim(-0.01, 0.5)
            ax.set_title(f"{label} {name}", fontsize=8)
    fig.suptitle(
        "Fig. 6.5: postures [s_x/s_z] in the thesis' signs (red dot: CoM; red lines: s = ±1); "
        "front views face the robot (its left on the right)",
        fontsize=9,
    )
    fig.tight_layout()
    return fig


def _fig_e1(out, tilts, per, n):
    plt = _plt()
    t = _time(n)
    fig, axes = plt.subplots(3, 2, figsize=(10, 7), sharex=True)
    obs = out["observations"]
    for a in range(2):
        axes[0, a].plot(t, np.degrees(tilts[0, :, a]))
        axes[0, a].set_ylabel(f"Θ_{'xy'[a]} (deg)")
        for name, style in (("closed", "-"), ("open", "r--")):
            i = per[name].start
            L = int(out["length"][i])
            axes[1, a].plot(t[:L], 100 * obs[i, :L, a], style, lw=0.8, label=name)
            axes[2, a].plot(t[:L], out["s"][i, :L, a], style, lw=0.8)
        axes[1, a].set_ylabel(f"mCoP_{'xz'[a]} (cm)")
        axes[1, a].axhline(100 * hoap2.SP_HALF[a], color="k", lw=0.5)
        axes[1, a].axhline(-100 * hoap2.SP_HALF[a], color="k", lw=0.5)
        axes[2, a].set_ylabel(f"s_{'xz'[a]}")
        for ax in axes[:, a]:
            ax.axvspan(5, 10, color="0.9")
            ax.axvspan(15, 20, color="0.9")
    axes[1, 0].legend(fontsize=7)
    axes[2, 0].set_xlabel("t (s)")
    axes[2, 1].set_xlabel("t (s)")
    fig.suptitle("E1: surfboard and wind (grey: W₁, W₂), first seed", fontsize=9)
    fig.tight_layout()
    return fig


def _fig_e2(out, err, strategy, n):
    plt = _plt()
    t = _time(n)
    fig, axes = plt.subplots(2, 2, figsize=(10, 5.5), sharex=True)
    styles = {"none": "r--", "ds": "C0-", "ss": "C2-"}
    for i, s in enumerate(strategy):
        L = int(out["length"][i])
        for a in range(2):
            axes[0, a].plot(t[:L], out["s"][i, :L, a], styles[s], lw=0.8, label=s)
            axes[1, a].plot(t[:L], 100 * err[i, :L, a], styles[s], lw=0.8)
    for a in range(2):
        axes[0, a].set_ylabel(f"s_{'xz'[a]}")
        axes[1, a].set_ylabel(f"e_{'xz'[a]} (cm)")
        axes[1, a].set_xlabel("t (s)")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle("E2: single support with a kick (Fig. 6.14)", fontsize=9)
    fig.tight_layout()
    return fig


def _fig_e3a(factors, ok, mse, out, refs, nf):
    plt = _plt()
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(10, 3.8))
    markers = ("o", "x", "^")
    for gi, g in enumerate(E3A_GAINS):
        sl = slice(gi * nf, (gi + 1) * nf)
        m = np.where(ok[sl], mse[sl] * 1e6, np.nan)
        ax.semilogy(factors, m, markers[gi], label=f"({g[0]:g}, {g[1]:g})")
        i1 = gi * nf + int(np.argmin(np.abs(factors - 1.0)))
        L = int(out["length"][i1])
        ax2.plot(
            100 * out["observations"][i1, :L, 1],
            100 * out["observations"][i1, :L, 0],
            lw=0.8,
            label=f"({g[0]:g}, {g[1]:g})",
        )
    i1 = int(np.argmin(np.abs(factors - 1.0)))  # the first gain's factor-1 row: every gain's target there
    ax2.plot(100 * refs[i1, :, 1], 100 * refs[i1, :, 0], "k", lw=1.2, label="target")
    ax.set_xlabel("link-length factor")
    ax.set_ylabel("x MSE (mm²), balanced runs only")
    ax.legend(fontsize=7)
    ax2.set_xlabel("mCoP_z (cm)")
    ax2.set_ylabel("mCoP_x (cm)")
    ax2.legend(fontsize=7)
    ax2.set_title("factor 1", fontsize=8)
    fig.suptitle("E3a: fixed synergies on scaled robots (Fig. 6.15)", fontsize=9)
    fig.tight_layout()
    return fig


def _fig_e3b(kp, kd, ok):
    plt = _plt()
    fig, ax = plt.subplots(figsize=(4.5, 4))
    P, D = np.meshgrid(kp, kd, indexing="ij")
    ax.scatter(P[ok], D[ok], c="g", s=25, label="balanced")
    ax.scatter(P[~ok], D[~ok], c="r", marker="x", s=20, label="fell")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("K_P")
    ax.set_ylabel("K_D")
    ax.legend(fontsize=7)
    ax.set_title("E3b: SS-KS on the kick (Fig. 6.16)", fontsize=9)
    return fig


def _fig_e4(res, refs, cases):
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, name in zip(axes, res, strict=True):
        out = res[name]
        for i in range(len(cases)):
            if cases[i][0] != "size":
                continue
            L = int(out["length"][i])
            ax.plot(
                100 * out["observations"][i, :L, 1],
                100 * out["observations"][i, :L, 0],
                lw=0.6,
                color="C0" if not out["fell"][i] else "C3",
            )
            ax.plot(100 * refs[i, :, 1], 100 * refs[i, :, 0], "k:", lw=0.5)
        ax.set_title(f"{name} (red: fell)", fontsize=9)
        ax.set_xlabel("mCoP_z (cm)")
        ax.set_ylabel("mCoP_x (cm)")
        ax.set_aspect("equal")
    fig.suptitle("E4: rounded rectangles of growing size (period 12 s)", fontsize=9)
    fig.tight_layout()
    return fig


# ---------------------------------------------------------------------------------------------
# Entry points

CLAIMS = {"figs": CLAIMS_FIGS, "e1": CLAIMS_E1, "e2": CLAIMS_E2, "e3a": CLAIMS_E3A, "e3b": CLAIMS_E3B, "e4": CLAIMS_E4}


def run_parts(
    args: ExperimentArgs, parts: Iterable[str] = PARTS, experiment: str = NAME, engine: str | None = None
) -> Report:
    """Run the selected parts (⊆ :data:`PARTS`) and collect their claims.

    Raises:
      ValueError: an unknown part or engine.
    """
    parts = tuple(parts)
    for p in parts:
        if p not in PARTS:
            raise ValueError(f"part {p!r} is not known; allowed: {', '.join(PARTS)}")
    engine = engine or ht.default_engine()
    if engine not in ht.ENGINES:
        raise ValueError(f"engine={engine!r}: allowed are {', '.join(ht.ENGINES)}")
    mode = QUICK if args.quick else FULL
    t0 = time.perf_counter()
    robot = ht.setup()
    claims, figures = [], {}
    data: dict[str, Any] = {
        "mode": mode.name,
        "parts": list(parts),
        "engine": engine,
        "build_s": robot.build_seconds,
        "wall_s": {},
    }
    for p in parts:
        start = time.perf_counter()
        if p == "figs":
            results, f, d = run_figs(robot, mode, engine)
        elif p == "e1":
            results, f, d = run_e1(robot, mode, engine, args.seed)
        else:
            results, f, d = {"e2": run_e2, "e3a": run_e3a, "e3b": run_e3b, "e4": run_e4}[p](robot, mode, engine)
        claims += evaluate(CLAIMS[p], results)
        figures |= f
        data[p] = {"results": results, **d}
        data["wall_s"][p] = time.perf_counter() - start
    data["wall_s"]["total"] = time.perf_counter() - t0
    return Report(
        experiment=experiment,
        quick=mode.quick,
        claims=claims,
        summary_md=_summary(data, engine, mode),
        figures=figures,
        data=data,
    )


def _summary(data: dict, engine: str, mode: Mode) -> str:
    lines = [
        f"Mode `{mode.name}`, engine `{engine}`; the synergy tables built in {data['build_s']:.1f} s "
        "(compile included).",
        "The robot is the HOAP-2 stand-in of `tasks/hoap2.py`; the servo lag (0.3 s) is the one constant set "
        "against the thesis (module docstring), so every E1–E4 number depends on the stand-in model.",
    ]
    if "e1" in data:
        r = data["e1"]["results"]
        lines.append(
            f"E1: the thesis' E3a gains (80, 0.1) fell in {100 * r['closed80_fell']:.0f} % of the seeds "
            f"(median {r['closed80_fall_s']:.1f} s, at W₁'s onset: the 5 N step moves the mCoP by centimetres at "
            "once and the fast loop's correction swings it over the edge). With (20, 0) the open and the closed "
            f"loop failed in {100 * r['fail_fraction']['open loop']:.0f} % and "
            f"{100 * r['fail_fraction']['closed loop']:.0f} % of the seeds, the first at {r['first_failure_s']:.1f} s "
            "(W₂ starts at 15 s): the "
            "7 N diagonal step at the torso (about 0.35 m up) shifts the CoP by about 2.5 cm along each axis "
            "at once, which a platform tilt's offset (open loop) or the loop's lean into the wind (closed loop) "
            "turns into an exit."
        )
    if "e2" in data:
        s0 = data["e2"]["results"]["s_single"]
        lines.append(
            f"E2: our DS-KS start parameters are s₀ = ({s0[0]:+.3f}, {-s0[1]:+.3f}) in the thesis' signs "
            "(thesis: (0, +0.195); its sign cannot be squared with Fig. 6.5 C, spec §5 item 9): the CoM "
            "over the left foot's centre, 3.9 cm from the SP centre, is 0.55 of the SP's half width."
        )
    lines.append("Wall times per part (s): " + ", ".join(f"{k} {v:.0f}" for k, v in data["wall_s"].items()))
    return "\n\n".join(lines)


def run(args: ExperimentArgs) -> Report:
    return run_parts(args)


def _part_runner(part: str):
    def run_part(args: ExperimentArgs) -> Report:
        return run_parts(args, (part,), experiment=f"{NAME}-{part}")

    return run_part


register(
    Experiment(
        name=NAME,
        description="kinematic synergies for humanoid balance: synergy figures, surfboard, kick, scaling, gains, "
        "online JPI",
        run=run,
        source="thesis Ch. 6 §6.2–6.4 (Figs. 6.5–6.8, 6.10–6.17)",
    )
)
for _part in PARTS:
    register(
        Experiment(
            name=f"{NAME}-{_part}",
            description=f"synergies reproduction, part {_part!r} only",
            run=_part_runner(_part),
            source="thesis Ch. 6 §6.2–6.4",
        )
    )
