"""The DMP constants the texts fix for their tasks, and the thesis Ch. 8 DMP baseline of each task.

The library keeps only the DMP formulations and their textbook constants
(:class:`mpjax.primitives.dmp.Preset`, :data:`mpjax.primitives.dmp.SCHAAL`) and the generic
baseline (:func:`mpjax.planning.dmp_baseline.make_setup`); the constants that belong to one task
live here and are passed in.

Notation as :mod:`mpjax.primitives.dmp` (α_s = α_x of the Pastor form; K basis functions per DoF;
τ the nominal temporal scaling, seconds):

* :data:`VIA_POINT` — thesis Table 8.2, task ``via-point``: Pastor form, K = 10, α_s = 1,
  α_z = 2, β_z = 0.9, τ = 0.1.
* :data:`BALANCE_4LINK` — thesis Table 8.5, task ``balance-4link``: Pastor form, K = 10,
  α_s = 1, α_z = 5, β_z = 5, τ = 1.
* :data:`GRASP` — the grasping spec's [P] defaults for the amplitude form (Kroemer et al. 2010,
  Eq. 3): α_z = 25, β_z = 6.25, α_x = 4.6, M = K = 25, τ = 3 s.
* :data:`EXPLORATION_RATE_VIA_POINT` = 0.05, :data:`EXPLORATION_RATE_BALANCE_4LINK` = 0.1 —
  thesis §8.5, CMA's exploration rate for the DMP baseline of each task, read as the initial step
  size σ₀ on the normalised parameters z (spec §5 item 15; :mod:`mpjax.planning.dmp_baseline`).
  PI²'s exploration std of w is derived from it (:func:`mpjax.planning.dmp_baseline.pi2_sigma`).

:func:`via_point_setup` and :func:`balance_4link_setup` are
:func:`~mpjax.planning.dmp_baseline.make_setup` with a task's constants: its preset, its final
goal (via-point g_T = ``params.final_goal``; balance upright, 0) and its controller (a unit
point mass is tracked by its acceleration; the 4-link chain by torque-constrained inverse
dynamics with the task's true model ``params.chain``).

**Chosen** for the 4-link chain: the constrained inverse dynamics runs 25 iterations of projected
*Newton* (:class:`~mpjax.primitives.tracking.ConstrainedIDConfig` ``(25, "newton")``), which
reaches the constrained optimum, rather than the projected gradient with the safe step 1/L. The
thesis (§8.6) writes only "an iterative gradient ascent … stopped after at most 25 iterations"
(step size not given) for a controller that "incorporates control constraints"; with the step
1/L, L = ‖M⁻¹‖²_F, 25 iterations stay near clipped inverse dynamics on this ill-conditioned
chain. Measured at the post-push state (q̈_des = −10 q̇): desired [−3.1, 18.3, −11.1, 1.2] rad/s²,
gradient ×25 [−26, 38, 17, −26], gradient ×10⁵ and Newton ×25 [−5.1, 17.2, −11.8, 1.2]; and
DMP-CMA (2 trials, 1500 episodes, the pmp-balance4 learner) ends at a mean best-so-far cost of
27033 with the gradient, 1971 with Newton (the thesis' final DMP cost: 993 ± 449).

References: G. Neumann, PhD thesis (TU Graz 2012), Ch. 8, Tables 8.2 and 8.5, §8.5;
O. Kroemer et al. (RAS 2010), Eq. 3.
"""

from __future__ import annotations

from typing import Any

from jax.typing import ArrayLike

from mpjax.planning import dmp_baseline
from mpjax.primitives import dmp, tracking
from mpjax.types import Task
from tasks.balance import Balance
from tasks.via_point import ViaPoint

VIA_POINT = dmp.Preset(formulation="pastor", n_basis=10, alpha_x=1.0, alpha_z=2.0, beta_z=0.9, tau=0.1)
"""Thesis Table 8.2: the via-point task's DMP."""

BALANCE_4LINK = dmp.Preset(formulation="pastor", n_basis=10, alpha_x=1.0, alpha_z=5.0, beta_z=5.0, tau=1.0)
"""Thesis Table 8.5: the 4-link balancing task's DMP (one transformation system per joint)."""

BALANCE_4LINK_ID = tracking.ConstrainedIDConfig(25, "newton")
"""The 4-link chain's torque-constrained inverse dynamics (module docstring: why Newton)."""

GRASP = dmp.Preset(formulation="amplitude", n_basis=25, alpha_z=25.0, beta_z=6.25, alpha_x=4.6, tau=3.0)
"""The grasping spec's [P] defaults: the amplitude-form DMP of a reach-to-grasp movement."""

EXPLORATION_RATE_VIA_POINT = 0.05  # thesis §8.5: the best rate found for the via-point DMP
EXPLORATION_RATE_BALANCE_4LINK = 0.1  # thesis §8.5: the balancing DMP


def via_point_setup(
    task: Task, *, goal: ArrayLike | None = None, **kwargs: Any
) -> tuple[dmp_baseline.Config, dmp_baseline.Params]:
    """The DMP baseline on the via-point task: Table 8.2's DMP tracked by its acceleration (u = q̈_des).

    Args:
      task: a ``via-point`` task (``registry.make("via-point", ...)``).
      goal: the point attractor g, () or (1,); default the task's final goal g_T.
      **kwargs: further arguments of :func:`mpjax.planning.dmp_baseline.make_setup`
        (``centers``, ``feedforward``, ``horizon``, DMP overrides, ...).

    Returns:
      (config, params) of :func:`~mpjax.planning.dmp_baseline.make_setup`.

    Raises:
      ValueError: a task that is not a via-point task, or what ``make_setup`` raises.
    """
    if not isinstance(task, ViaPoint):
        raise ValueError(f"task={task.spec.name!r} must be a via-point task (tasks.via_point.ViaPoint)")
    goal = task.params.final_goal if goal is None else goal
    return dmp_baseline.make_setup(task, VIA_POINT, goal=goal, **kwargs)


def balance_4link_setup(
    task: Task, *, goal: ArrayLike | None = None, **kwargs: Any
) -> tuple[dmp_baseline.Config, dmp_baseline.Params]:
    """The DMP baseline on the 4-link balancing task: Table 8.5's DMP tracked by torque-constrained
    inverse dynamics with the task's true chain model.

    Args:
      task: a ``balance-4link`` task (``registry.make("balance-4link", ...)``).
      goal: the point attractor g, () or (4,) joint angles; default upright, 0.
      **kwargs: further arguments of :func:`mpjax.planning.dmp_baseline.make_setup`
        (``controller``, ``horizon``, DMP overrides, ...); ``id_config`` defaults to
        :data:`BALANCE_4LINK_ID` (projected Newton, module docstring).

    Returns:
      (config, params) of :func:`~mpjax.planning.dmp_baseline.make_setup`.

    Raises:
      ValueError: a task that is not a 4-link balancing task, or what ``make_setup`` raises.
    """
    if not (isinstance(task, Balance) and task.config.n_links == 4):
        raise ValueError(f"task={task.spec.name!r} must be a 4-link balancing task (balance-4link)")
    goal = 0.0 if goal is None else goal
    kwargs.setdefault("id_config", BALANCE_4LINK_ID)
    return dmp_baseline.make_setup(task, BALANCE_4LINK, goal=goal, model=task.params.chain, **kwargs)


__all__ = [
    "BALANCE_4LINK",
    "BALANCE_4LINK_ID",
    "EXPLORATION_RATE_BALANCE_4LINK",
    "EXPLORATION_RATE_VIA_POINT",
    "GRASP",
    "VIA_POINT",
    "balance_4link_setup",
    "via_point_setup",
]
