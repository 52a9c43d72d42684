"""Reproduction ``balance-push``: thesis Table 8.6, the 4-link push response.

Claim source: thesis Ch. 8, Table 8.6 — a push F (N·s) from behind at the shoulder of the
4-link humanoid makes the joints jump to the velocities arm −0.4·10⁻²F, hip +5.1·10⁻²F,
knee −7.4·10⁻²F, ankle +1.2·10⁻²F (rad/s). The thesis gives no segment data; our model
(:func:`mpjax.dynamics.nlink.four_link_balancer`) is an anthropometric chain fitted to
these numbers by ``scripts/fit_balance4.py``, so this reproduction measures how close a
physically consistent 70 kg, 2 m chain gets to them with Δq̇ = M(q)⁻¹ Jᵀ F.

Band: ±15 % of the paper's value, or ±0.1·10⁻² per N·s for the small arm value. The band
was set knowing the fit; it is the precision one can expect of a four-segment model whose
lengths and masses stay within anthropometric ranges (an unconstrained fit matches all
four numbers to < 1 % with implausible segments, e.g. a thigh half as long as the shank).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from mpjax.dynamics import nlink
from mpjax.dynamics.integrators import integrate
from mpjax.host.claims import ClaimSpec, Within, evaluate, table
from mpjax.host.report import Report
from tasks import registry
from tasks.experiments import Experiment, ExperimentArgs, register

PAPER_PER_NS = {"arm": -0.4e-2, "hip": 5.1e-2, "knee": -7.4e-2, "ankle": 1.2e-2}  # Table 8.6
CHAIN_INDEX = {"ankle": 0, "knee": 1, "hip": 2, "arm": 3}
FORCE = 25.0  # N·s, all Ch. 8 experiments


# Table 8.6, one claim per joint: ours is the model's jump per N·s (results["jump"][joint]).
CLAIMS = table(
    ClaimSpec(
        f"table8.6-{joint}",
        f"{joint} velocity jump per N·s of a shoulder push (Table 8.6)",
        paper,
        Within(rel=0.15, abs=0.1e-2),
        ours=("jump", joint),
    )
    for joint, paper in PAPER_PER_NS.items()
)


def run(args: ExperimentArgs) -> Report:
    task = registry.make("balance-4link", push_low=FORCE, push_high=FORCE, control_noise_std=0.0)
    state = task.reset(jax.random.PRNGKey(args.seed))
    jump = np.asarray(state.x[4:]) / FORCE  # per N·s, chain order
    results = {"jump": {joint: float(jump[CHAIN_INDEX[joint]]) for joint in PAPER_PER_NS}}
    return Report(
        experiment="balance-push",
        quick=args.quick,
        claims=evaluate(CLAIMS, results),
        summary_md=_summary(task, jump),
        figures={"push_response": _figure(task, jump)},
        data={"jump_per_ns_chain_order": jump.tolist(), "force": FORCE},
    )


def _summary(task, jump: np.ndarray) -> str:
    p = task.params.chain
    return "\n".join(
        [
            "Model (chain order ankle, knee, hip, shoulder; `mpjax.dynamics.nlink.four_link_balancer`):",
            "",
            "| segment | length m | mass kg | CoM from joint m | inertia kg·m² |",
            "|---|---|---|---|---|",
            *(
                f"| {seg} | {float(p.length[i]):.3f} | {float(p.mass[i]):.2f} | {float(p.com[i]):.3f} | "
                f"{float(p.inertia[i]):.3f} |"
                for i, seg in enumerate(("shank", "thigh", "trunk+head", "arms"))
            ),
            "",
            f"At F = {FORCE:g} N·s: Δq̇ = "
            + ", ".join(
                f"{j} {FORCE * float(jump[CHAIN_INDEX[j]]):+.3f} (paper {FORCE * v:+.3f})"
                for j, v in PAPER_PER_NS.items()
            )
            + " rad/s.",
        ]
    )


def _figure(task, jump):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(10, 4), gridspec_kw={"width_ratios": (1.4, 1)})
    joints = list(PAPER_PER_NS)
    x = np.arange(len(joints))
    ax.bar(x - 0.2, [100 * PAPER_PER_NS[j] for j in joints], 0.4, label="thesis Table 8.6")
    ax.bar(x + 0.2, [100 * jump[CHAIN_INDEX[j]] for j in joints], 0.4, label="mpjax model")
    ax.set_xticks(x, joints)
    ax.set_ylabel("joint-velocity jump (10⁻² rad/s per N·s)")
    ax.axhline(0, color="k", lw=0.5)
    ax.legend(fontsize=8)
    # The free chain after the push with zero torque and no joint limits, every 50 ms.
    p, dt = task.params.chain, 0.01
    x = task.reset(jax.random.PRNGKey(0)).x
    zero = jnp.zeros((4,), x.dtype)
    advance = jax.jit(lambda x: integrate(lambda s, u: nlink.derivative(p, s, u), x, zero, dt, "rk4"))
    for k in range(9):
        pts = np.asarray(nlink.joint_positions(p, x[:4]))
        label = f"{50 * k} ms" if k % 4 == 0 else None
        ax2.plot(pts[:, 0], pts[:, 1], "-o", ms=2, color=plt.cm.viridis(k / 9), label=label)
        for _ in range(5):
            x = advance(x)
    ax2.legend(fontsize=7)
    ax2.set_xlim(-1.0, 1.0)
    ax2.set_aspect("equal")
    ax2.set_title("free chain after a 25 N·s push (pushed along +x)", fontsize=9)
    fig.tight_layout()
    return fig


register(
    Experiment(
        name="balance-push",
        description="4-link humanoid push response vs thesis Table 8.6",
        run=run,
        source="thesis Ch. 8, Table 8.6",
    )
)
