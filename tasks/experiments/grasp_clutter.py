"""Reproduction ``grasp-clutter``: Kroemer et al. (2010) Sec. 4.2.2, the reactive controller in clutter.

Grasp attempts with the reactive DMP controller (:mod:`mpjax.grasping.controller`) in cluttered
MJX scenes (:mod:`tasks.grasp_scene`, 3–6 static boxes and cylinders 5–15 cm from the object),
each paired with its counterfactual: the same attempt (same scene, start, grasp, placement and
perception noise) without detractors and with the demonstrated, unpreshaped finger goals.

Claims (seed Sec. 4.2.2; spec §6.2, §7 item 6):

* "the hand only came into contact with the clutter in an estimated 8.3% of the grasp attempts"
  with the reactive controller, against "85.4%" without it, "a factor of ten";
* "The fingers always opened sufficiently to accept the object without colliding with it":
  no finger–object contact before the closing;
* Fig. 10: the preshape adapts to flat, slanted, handle, arched-handle, knob and extreme-point
  geometries and "consistently placed the fingers close enough to the object" — one finger's
  contact-line preshape against six synthetic edgel sets in its frame (:func:`preshape_cases`;
  no physics), the flex goals' spread and the largest fingertip–surface distance (≤ 2.5 cm);
* Figs. 6 and 7: "by taking the absolute value of the amplitude, the approach direction is never
  reversed", and the robust amplitude (η = 0.25) keeps a goal beyond the training one inside the
  workspace where a = g − y0 overshoots it (:func:`amplitude_study`; no physics).

**Chosen** (the texts are silent; spec §8.4 item 20): an attempt "contacts the clutter" when
any hand geom touches any clutter geom during the reach (stage 0, the approach; the closing and
lift are not the approach); the counterfactual re-runs the approach from the same start
(the spec's first variant) rather than reversing along the approach axis after the grasp.
Grasps: perturbed designed grasps (:func:`tasks.grasp_task.perturbed_grasps`, 1 cm and 10° per
axis around 1–2 hand-designed poses per object), the learner's demonstration region, in S
scenes (clutter seeds) per object. Bands: the contact rates within ±10 percentage points (the
paper's are estimates from 325 real attempts, whose clutter layouts we do not know), the factor
within ±50 % (its rates' small base makes it volatile), finger–object contacts at most 2 %.

**Engine**: MJX on an accelerator, MuJoCo C on a CPU (the same controller in NumPy,
:mod:`tasks.grasp_mujoco`; ``MPJAX_GRASP_ENGINE`` overrides), as ``grasp-learning`` chooses.

``--quick``: the box, 2 scenes × 4 grasps (8 pairs); full: the three objects, 20 scenes × 10
grasps each (600 pairs, 1200 attempts); ``--trials N`` sets the scenes per object.
"""

from __future__ import annotations

import dataclasses
import math
import time
import types

import jax
import jax.numpy as jnp
import numpy as np

from mpjax.grasping import controller, reactive
from mpjax.host.claims import AtLeast, AtMost, ClaimSpec, Within, evaluate, table
from mpjax.host.report import Report
from mpjax.primitives import dmp
from tasks import grasp_scene, grasp_task
from tasks.experiments import Experiment, ExperimentArgs, register

NAME = "grasp-clutter"
PAPER = {"reactive": 0.083, "counterfactual": 0.854}
PAPER["factor"] = PAPER["counterfactual"] / PAPER["reactive"]
CHUNK = 512  # attempts per compiled call (memory on a CPU)

CLAIMS = table(
    ClaimSpec(
        "sec4.2.2-reactive-contacts",
        "hand–clutter contact rate during the approach, reactive controller",
        PAPER["reactive"],
        Within(abs=0.10),
        ours=("all", "reactive_clutter"),
    ),
    ClaimSpec(
        "sec4.2.2-counterfactual-contacts",
        "hand–clutter contact rate, the same approach without detractors and preshape",
        PAPER["counterfactual"],
        Within(abs=0.10),
        ours=("all", "counterfactual_clutter"),
    ),
    ClaimSpec(
        "sec4.2.2-factor",
        "the reactive controller cuts clutter contacts by a factor of ≈ 10 (85.4 / 8.3)",
        PAPER["factor"],
        Within(rel=0.5),
        ours=("all", "factor"),
    ),
    ClaimSpec(
        "sec4.2.2-fingers-open",
        "finger–object contacts before the closing (reactive), share of attempts",
        "none (“always opened sufficiently”)",
        AtMost(0.02),
        ours=("all", "reactive_object_contact"),
    ),
    ClaimSpec(
        "fig10-preshape-adapts",
        "the preshape adapts to the geometry: spread of the flex goals over the six Fig. 10 cases (rad)",
        "adapts visibly",
        AtLeast(0.3),
        ours=("preshape", "flex_range"),
    ),
    ClaimSpec(
        "fig10-tips-near-surface",
        "the preshaped fingertip ends near the surface in every Fig. 10 case: largest tip–edgel distance (m)",
        "“close enough to the object for a controlled grasp”",
        AtMost(0.025),
        ours=("preshape", "max_tip_to_surface"),
    ),
    ClaimSpec(
        "fig6-7-never-reversed",
        "the robust amplitude never reverses the approach: reversed final approaches over the Fig. 6 goals "
        "and the Fig. 7 semicircle (11 cases; the standard a = g − y0 for comparison)",
        0,
        AtMost(0),
        ours=("amplitude", "robust_reversed"),
        shown=lambda r: f"{r['amplitude']['robust_reversed']} (standard: {r['amplitude']['standard_reversed']})",
    ),
    ClaimSpec(
        "fig6-stays-inside",
        "goal 0.1 (twice the training goal): the robust trajectory's overshoot past the goal over the standard's",
        "inside the workspace where the standard leaves it",
        AtMost(0.8),
        ours=("amplitude", "overshoot_ratio"),
    ),
    ClaimSpec(
        "fig7-approach-direction",
        "Fig. 7: the robust reach arrives along the desired approach: largest angle of the final approach (deg)",
        "along the grey lines",
        AtMost(5.0),
        ours=("amplitude", "robust_max_angle_deg"),
    ),
)


def _slice_task(task, task_axes, sl: slice):
    """The task with its per-attempt fields (``task_axes`` 0) cut to ``sl``."""
    leaves, treedef = jax.tree.flatten(task)
    axes = jax.tree.leaves(task_axes, is_leaf=lambda x: x is None)
    return jax.tree.unflatten(treedef, [x[sl] if a == 0 else x for x, a in zip(leaves, axes, strict=True)])


def _object_study(obj: str, n_scenes: int, n_grasps: int, seed: int, engine: str = "mjx") -> dict:
    """Pairs of attempts (reactive, counterfactual) over ``n_scenes`` × ``n_grasps`` for one object."""
    scenes = [grasp_scene.make_scene(obj, seed=seed * 1000 + s) for s in range(n_scenes)]
    config = grasp_task.controller_config(scenes[0])
    params = grasp_task.default_params(config)
    policy = controller.ReactiveGrasp(config)
    pos, rot, _ = grasp_task.perturbed_grasps(seed, obj, n_scenes * n_grasps)
    which = np.repeat(np.arange(n_scenes), n_grasps)
    n = len(which)
    keys = jax.random.split(jax.random.PRNGKey(seed), n)
    # each pair: attempt i (reactive) and n + i (its counterfactual), same scene and key
    both = np.concatenate([which, which])
    task, task_axes, scene_edgels = grasp_task.scene_batch(scenes, config, both)
    flags = np.concatenate([np.ones(n), np.zeros(n)])
    batch = grasp_task.attempts(scene_edgels, np.concatenate([pos, pos]), np.concatenate([rot, rot]), flags)
    all_keys = jnp.concatenate([keys, keys])
    t0 = time.perf_counter()
    if engine == "mujoco":
        from tasks.grasp_mujoco import MujocoPeer

        peer = MujocoPeer(scenes, config, params)

        def run_chunk(sl: slice) -> dict:
            res = peer.run(all_keys[sl], jax.tree.map(lambda x: x[sl], batch), both[sl])
            return {k: v for k, v in res.items() if k != "finite"}
    else:

        def run_chunk(sl: slice) -> dict:
            res, _ = grasp_task.run(
                all_keys[sl],
                _slice_task(task, task_axes, sl),
                policy,
                params,
                jax.tree.map(lambda x: x[sl], batch),
                task_axes=task_axes,
            )
            return {f.name: np.asarray(getattr(res, f.name)) for f in dataclasses.fields(res)}

    parts = [run_chunk(slice(start, min(start + CHUNK, 2 * n))) for start in range(0, 2 * n, CHUNK)]
    if engine == "mujoco":
        peer.close()
    out = types.SimpleNamespace(**{k: np.concatenate([p[k] for p in parts]) for k in parts[0]})
    wall = time.perf_counter() - t0
    react, cf = (
        types.SimpleNamespace(**{k: v[s] for k, v in vars(out).items()}) for s in (slice(0, n), slice(n, 2 * n))
    )
    rate_r, rate_c = float(np.mean(react.clutter_contact)), float(np.mean(cf.clutter_contact))
    return {
        "pairs": n,
        "scenes": n_scenes,
        "reactive_clutter": rate_r,
        "counterfactual_clutter": rate_c,
        "factor": rate_c / rate_r if rate_r > 0 else float("inf"),
        "reactive_object_contact": float(np.mean(react.object_contact)),
        "counterfactual_object_contact": float(np.mean(cf.object_contact)),
        "reactive_clutter_steps": float(np.mean(react.clutter_steps)),
        "counterfactual_clutter_steps": float(np.mean(cf.clutter_steps)),
        "reactive_success": float(np.mean(react.success)),
        "counterfactual_success": float(np.mean(cf.success)),
        "reactive_reward": float(np.mean(react.reward)),
        "counterfactual_reward": float(np.mean(cf.reward)),
        "preshape_from_line": float(np.mean(react.used_line)),
        "feasible": float(np.mean(react.feasible)),
        "unfinished": int(np.sum(~out.finished & out.feasible)),
        "wall_s": wall,
        "attempts_per_s": 2 * n / wall,
    }


# ---------------------------------------------------------------------------------------------
# Fig. 10: the preshape of one finger against six geometries (no physics: the contact line alone)


def _edge(a, b, n: int = 8, z=(0.0,)) -> tuple[np.ndarray, np.ndarray]:
    """Edgels along the segment a → b (finger frame), repeated at the z offsets given."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    t = (np.arange(n) + 0.5) / n
    pts = a[None, :] + t[:, None] * (b - a)[None, :]
    d = (b - a) / np.linalg.norm(b - a)
    pts = np.concatenate([pts + np.array([0.0, 0.0, dz]) for dz in z])
    return pts, np.broadcast_to(d, pts.shape).copy()


def _arc(center, radius, a0, a1, plane: str = "xy", n: int = 12) -> tuple[np.ndarray, np.ndarray]:
    phi = np.linspace(a0, a1, n)
    c, s_ = np.cos(phi), np.sin(phi)
    zero = np.zeros_like(phi)
    if plane == "xy":
        pts = np.stack([center[0] + radius * c, center[1] + radius * s_, zero + center[2]], 1)
        tan = np.stack([-s_, c, zero], 1)
    else:  # "yz": a circle in the plane across the finger at depth center[0]
        pts = np.stack([zero + center[0], center[1] + radius * c, center[2] + radius * s_], 1)
        tan = np.stack([zero, -s_, c], 1)
    return pts, tan


def preshape_cases() -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Fig. 10's six geometries as edgels in a finger's frame (x_f depth along the approach, y_f
    outwards, z_f across the finger's plane; metres). The finger's knuckle is the origin; its tip
    sweeps from (0.04, 0.11) at flex 0 down and inwards."""
    across = (-0.01, 0.0, 0.01)
    flat = _edge([0.04, -0.005, 0.0], [0.13, -0.005, 0.0], z=across)
    slant = _edge([0.04, 0.055, 0.0], [0.13, 0.003, 0.0], z=across)
    handle = tuple(
        np.concatenate(p)
        for p in zip(
            _edge([0.10, 0.013, -0.02], [0.10, 0.013, 0.02], 4),
            _edge([0.10, -0.013, -0.02], [0.10, -0.013, 0.02], 4),
            _edge([0.087, 0.0, -0.02], [0.087, 0.0, 0.02], 4),
            strict=True,
        )
    )
    arch = _arc((0.11, 0.0, 0.0), 0.035, math.pi / 2, 3 * math.pi / 2)
    knob = tuple(
        np.concatenate(p)
        for p in zip(
            _arc((0.07, 0.0, 0.0), 0.025, 0.0, 2 * math.pi, "yz", 24),
            _arc((0.085, 0.0, 0.0), 0.025, 0.0, 2 * math.pi, "yz", 24),
            strict=True,
        )
    )
    extreme = _edge([0.02, 0.09, 0.0], [0.07, 0.09, 0.0], 6, z=across)
    return {
        "A flat": flat,
        "B slanted": slant,
        "C handle": handle,
        "D arched handle": arch,
        "E knob": knob,
        "F extreme point": extreme,
    }


def preshape_study(config: controller.ControllerConfig) -> dict:
    """The preshape of each Fig. 10 case: flex, whether a line was used, the tip's distance to the
    nearest edgel (in the finger's plane) after the preshape and after the clearance."""
    out = {}
    for name, (v, e) in preshape_cases().items():
        vv, ee = jnp.asarray(v, jnp.float32), jnp.asarray(e, jnp.float32)
        valid = jnp.ones(vv.shape[0], bool)
        flex, used = reactive.preshape_flex(config.preshape, config.finger, vv, ee, valid, jnp.asarray(0.8))
        _, _, n, c, _, coherence = reactive.contact_line(config.preshape, vv, ee, valid)
        goal = max(float(flex) - config.clearance, 0.0) if bool(used) else float(flex)
        tip = np.asarray(config.finger.tip(jnp.asarray(goal)))
        out[name] = {
            "flex": goal,
            "line_flex": float(flex),
            "used_line": bool(used),
            "coherence": float(coherence),
            "line": (np.asarray(n).tolist(), float(c)),
            "tip": tip.tolist(),
            "tip_to_surface": float(np.min(np.linalg.norm(v[:, :2] - tip[None, :], axis=1))),
        }
    flexes = [d["flex"] for d in out.values()]
    return {
        "cases": out,
        "flex_range": float(max(flexes) - min(flexes)),
        "max_tip_to_surface": max(d["tip_to_surface"] for d in out.values()),
    }


def _preshape_figure(config: controller.ControllerConfig, study: dict):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 3, figsize=(9, 6), sharex=True, sharey=True)
    for ax, (name, (v, _)) in zip(axes.ravel(), preshape_cases().items(), strict=True):
        d = study["cases"][name]
        ax.scatter(v[:, 1], v[:, 0], s=8, c="C1", label="edgels (projected)")
        for flex, style, label in ((d["flex"], "-", "preshape"), (0.0, ":", "flex 0")):
            a1, a2 = flex, flex * (1 + config.finger.coupling) + config.finger.bend
            knee = (config.finger.proximal * math.sin(a1), config.finger.proximal * math.cos(a1))
            tip = (knee[0] + config.finger.distal * math.sin(a2), knee[1] + config.finger.distal * math.cos(a2))
            ax.plot(
                [0, knee[1], tip[1]], [0, knee[0], tip[0]], style, color="C0", lw=2 if style == "-" else 1, label=label
            )
        (nx, ny), c = d["line"]  # n·(x, y) = c: through c·n along (−n_y, n_x)
        t = np.array([-0.3, 0.3])
        ax.plot(c * ny + t * nx, c * nx - t * ny, "--", color="0.5", lw=1, label="contact line")
        ax.set_title(f"{name}: flex {d['flex']:.2f}" + ("" if d["used_line"] else " (demo)"), fontsize=9)
        ax.set_xlim(-0.07, 0.14)
        ax.set_ylim(0.16, -0.01)
        ax.set_aspect("equal")
    for ax in axes[-1]:
        ax.set_xlabel("y_f (outwards), m")
    for ax in axes[:, 0]:
        ax.set_ylabel("x_f (along the approach), m")
    axes[0, 0].legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    return fig


# ---------------------------------------------------------------------------------------------
# Figs. 6 and 7: the robust amplitude (no physics: the DMPs alone)

FIG6_GOALS = (0.1, -0.05)  # the seed's Fig. 6: a goal beyond the training one, a negative goal
FIG7_RADIUS, FIG7_GOALS = 0.3, 9  # goals on a semicircle around the start, one approach direction


def _standard_amplitude(goal, start, train_goal, train_start):
    """The standard generalisation a = g − y0 in the convention of an amplitude-form DMP trained
    with |g_T − y0_T| (:func:`mpjax.primitives.dmp.imitate`): its sign relative to the training
    displacement's (a negative a mirrors the forcing term)."""
    sign = jnp.where(train_goal == train_start, 1.0, jnp.sign(train_goal - train_start))
    return (goal - start) * sign


def _final_direction(yd: np.ndarray) -> np.ndarray:
    """The mean velocity over 80–97 % of the movement (the final approach), (…, D)."""
    n = yd.shape[0]
    return yd[int(0.8 * n) : int(0.97 * n)].mean(axis=0)


def amplitude_study(config: controller.ControllerConfig, demo: dmp.Params) -> dict:
    """Fig. 6 in 1-D and Fig. 7 with the controller's reach DMP, robust (η) vs standard amplitude.

    Fig. 6: a 1-D DMP trained on a reach from 0 to 0.05 that ends from above (it rises 1.2 cm
    past its goal and comes back, as a hand comes down onto an object), generalised to the goals
    0.1 and −0.05. Fig. 7: the controller's 3 reach DMPs (the committed demonstration, η =
    ``config.eta``) from the origin to :data:`FIG7_GOALS` goals on a semicircle of radius
    :data:`FIG7_RADIUS` in the x–y plane (−90° … 90°), every one approached along +y (the
    paper's figure draws one approach direction per goal; one for all makes the goals behind
    the start the hard half). "Reversed": the final approach velocity points against the
    demonstrated (Fig. 6) or desired (Fig. 7) direction.
    """
    eta = config.eta
    roll = jax.jit(dmp.rollout, static_argnums=0)  # one compile per DMP shape for all cases
    cfg1 = dataclasses.replace(config.dmp, n_dims=1, dt=0.01, n_steps=200)  # a 1-D DMP, 2 s
    u = np.linspace(0.0, 1.0, 201)
    line = 0.05 * (u**3 * (10.0 - 15.0 * u + 6.0 * u**2)) + 0.12 * u**2 * (1.0 - u)
    p1 = dmp.imitate(cfg1, jnp.asarray(line[:, None], jnp.float32), dt=0.01, tau=2.0)
    demo_dir = float(np.sign(_final_direction(np.gradient(line)[:, None])[0]))
    fig6: dict = {"demo": line.tolist(), "demo_overshoot": float(line.max() - line[-1])}
    for g in FIG6_GOALS:
        gg = jnp.asarray([g], jnp.float32)
        amps = {
            "standard": _standard_amplitude(gg, p1.y0, p1.goal, p1.y0),
            "robust": reactive.robust_amplitude(gg, p1.y0, p1.goal, p1.y0, eta),
        }
        for name, a in amps.items():
            tr = roll(cfg1, dataclasses.replace(p1, goal=gg, amplitude=a))
            y, yd = np.asarray(tr.y[:, 0]), np.asarray(tr.yd[:, 0])
            fig6[f"{g}/{name}"] = {
                "y": y.tolist(),
                "overshoot": float(y.max() - g),
                "reversed": bool(np.sign(_final_direction(yd[:, None])[0]) != demo_dir),
                "end_error": float(abs(y[-1] - g)),
            }
    cfg = config.dmp
    approach = np.array([0.0, 1.0, 0.0])
    start = jnp.zeros(3, jnp.float32)
    fig7: dict = {"goals": [], "standard": [], "robust": []}
    for k in range(FIG7_GOALS):
        phi = -math.pi / 2 + math.pi * k / (FIG7_GOALS - 1)
        goal = FIG7_RADIUS * np.array([math.cos(phi), math.sin(phi), 0.0])
        frame = reactive.task_frame(start, jnp.asarray(goal, jnp.float32), jnp.asarray(approach, jnp.float32))
        y0 = jnp.concatenate([frame.T @ start, demo.y0[3:]])
        g = jnp.concatenate([frame.T @ jnp.asarray(goal, jnp.float32), demo.goal[3:]])
        fig7["goals"].append(goal.tolist())
        amps = {
            "standard": _standard_amplitude(g, y0, demo.goal, demo.y0),
            "robust": reactive.robust_amplitude(g, y0, demo.goal, demo.y0, eta),
        }
        for name, a in amps.items():
            params = dataclasses.replace(
                demo, y0=y0, goal=g, amplitude=a, yd0=jnp.zeros_like(y0), tau=jnp.asarray(config.tau, jnp.float32)
            )
            tr = roll(cfg, params)
            world = np.asarray(tr.y[:, :3]) @ np.asarray(frame).T
            v = _final_direction(np.asarray(tr.yd[:, :3]) @ np.asarray(frame).T)
            angle = math.degrees(math.acos(float(np.clip(v @ approach / np.linalg.norm(v), -1.0, 1.0))))
            fig7[name].append(
                {
                    "path": world[:, :2].tolist(),
                    "approach_angle_deg": angle,
                    "reversed": angle > 90.0,
                    "end_error": float(np.linalg.norm(world[-1] - goal)),
                    "reach": float(np.max(np.linalg.norm(world, axis=1))),
                }
            )
    out = {"fig6": fig6, "fig7": fig7, "eta": eta}
    for name in ("standard", "robust"):
        rev = [fig6[f"{g}/{name}"]["reversed"] for g in FIG6_GOALS] + [d["reversed"] for d in fig7[name]]
        out[f"{name}_reversed"] = int(sum(rev))
        out[f"{name}_max_angle_deg"] = max(d["approach_angle_deg"] for d in fig7[name])
        out[f"{name}_max_end_error"] = max(d["end_error"] for d in fig7[name])
        out[f"{name}_reach"] = max(d["reach"] for d in fig7[name])
    out["cases"] = len(FIG6_GOALS) + FIG7_GOALS
    out["overshoot_ratio"] = fig6["0.1/robust"]["overshoot"] / fig6["0.1/standard"]["overshoot"]
    return out


def _amplitude_figure(study: dict):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a6, a7) = plt.subplots(1, 2, figsize=(9, 3.8))
    f6 = study["fig6"]
    t = np.linspace(0.0, 2.0, len(f6["demo"]))
    a6.plot(t, f6["demo"], "k:", label="trained (to 0.05)")
    for g, color in zip(FIG6_GOALS, ("k", "0.55"), strict=True):
        for name, style, label in (("standard", "--", "a = g − y0"), ("robust", "-", f"robust, η = {study['eta']}")):
            y = f6[f"{g}/{name}"]["y"]
            a6.plot(np.linspace(0, 2, len(y)), y, style, color=color, label=f"goal {g}: {label}")
    a6.set(xlabel="t (s)", ylabel="y", title="Fig. 6: the amplitude transform (1-D)")
    a6.legend(fontsize=6)
    f7 = study["fig7"]
    for name, style in (("standard", "--"), ("robust", "-")):
        for k, d in enumerate(f7[name]):
            p = np.asarray(d["path"])
            a7.plot(p[:, 0], p[:, 1], style, color=f"C{k}", lw=1, label=None if k else name)
    for goal in f7["goals"]:
        a7.plot([goal[0], goal[0]], [goal[1] - 0.08, goal[1]], color="0.8", lw=3, zorder=0)
    a7.plot(0, 0, "ko")
    a7.set(xlabel="x (m)", ylabel="y (m)", title="Fig. 7: reach DMPs, approach along +y", aspect="equal")
    a7.legend(fontsize=7)
    fig.tight_layout()
    return fig


def run(args: ExperimentArgs) -> Report:
    quick = args.quick
    objects = ("box",) if quick else grasp_scene.OBJECTS
    n_scenes = args.trials or (2 if quick else 20)
    n_grasps = 4 if quick else 10
    engine = grasp_task.default_engine()
    data: dict = {"objects": {}, "device": jax.devices()[0].device_kind, "engine": engine}
    for obj in objects:
        data["objects"][obj] = _object_study(obj, n_scenes, n_grasps, args.seed, engine)
    per = data["objects"].values()
    pairs = sum(d["pairs"] for d in per)

    def pooled(key: str) -> float:
        return sum(d[key] * d["pairs"] for d in per) / pairs

    skip = ("pairs", "scenes", "factor", "unfinished", "wall_s", "attempts_per_s")
    pool = {k: pooled(k) for k in next(iter(per)) if k not in skip}
    rate = pool["reactive_clutter"]
    pool["factor"] = pool["counterfactual_clutter"] / rate if rate > 0 else float("inf")
    pool["pairs"] = pairs
    data["all"] = pool
    config = grasp_task.controller_config(grasp_scene.make_scene("box", seed=0, n_clutter=0))
    data["preshape"] = preshape_study(config)
    data["amplitude"] = amplitude_study(config, grasp_task.demonstration(config))
    return Report(
        experiment=NAME,
        quick=quick,
        claims=evaluate(CLAIMS, data),
        summary_md=_summary(data, quick),
        figures={
            "clutter_contacts": _figure(data),
            "fig10_preshapes": _preshape_figure(config, data["preshape"]),
            "fig6_fig7_amplitude": _amplitude_figure(data["amplitude"]),
        },
        data=data,
    )


def _summary(data: dict, quick: bool) -> str:
    lines = [
        f"Mode `{'quick' if quick else 'full'}`: {data['all']['pairs']} pairs of attempts (reactive, counterfactual) "
        f"on {data['device']} (physics: {data['engine']}).",
        "",
        "| object | pairs | clutter contact, reactive | without (counterfactual) | factor "
        "| finger–object before closing | lifted (reactive / without) | mean reward (reactive / without) "
        "| preshape from a line | attempts/s |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for obj, d in data["objects"].items():
        lines.append(
            f"| {obj} | {d['pairs']} | {d['reactive_clutter']:.1%} | {d['counterfactual_clutter']:.1%} "
            f"| {d['factor']:.1f} "
            f"| {d['reactive_object_contact']:.1%} | {d['reactive_success']:.0%} / {d['counterfactual_success']:.0%} "
            f"| {d['reactive_reward']:.2f} / {d['counterfactual_reward']:.2f} | {d['preshape_from_line']:.0%} "
            f"| {d['attempts_per_s']:.2f} |"
        )
    return "\n".join(lines)


def _figure(data: dict):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    objs = list(data["objects"])
    x = np.arange(len(objs))
    fig, ax = plt.subplots(figsize=(5.5, 3.5))
    r = [data["objects"][o]["reactive_clutter"] for o in objs]
    c = [data["objects"][o]["counterfactual_clutter"] for o in objs]
    ax.bar(x - 0.2, r, 0.4, label="reactive controller")
    ax.bar(x + 0.2, c, 0.4, label="without detractors, preshape")
    ax.axhline(PAPER["reactive"], color="C0", ls="--", lw=1, label="paper 8.3 %")
    ax.axhline(PAPER["counterfactual"], color="C1", ls="--", lw=1, label="paper 85.4 %")
    ax.set(xticks=x, xticklabels=objs, ylabel="attempts with a hand–clutter contact", ylim=(0, 1))
    ax.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    return fig


register(
    Experiment(
        name=NAME,
        description="reactive grasp controller in clutter: contact rates with and without it (Sec. 4.2.2)",
        run=run,
        source="Kroemer et al. 2010 Sec. 4.2.2",
    )
)
