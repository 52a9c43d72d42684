r"""Kinematic synergies (KS) for humanoid balance: the offline look-up table and its interpolation.

Thesis Ch. 6 (§6.2–6.3); spec ``thesis_part2_dmp_synergies.md`` §2.1–2.4, §5 items 10–11.

Notation: q ∈ ℝⁿ the robot's joint angles (n = 25 for the HOAP-2 stand-in), q_init the initial
posture, the KS joints (m = 12 leg joints in double support, 6 stance-leg joints in single
support), s ∈ [−1, 1] a KS parameter, y the projected CoM (pCoM) in the support-polygon (SP)
frame, k_a the half extent of the SP along axis a (s = ±1 are the SP borders).

* Definition 1 (eq. 6.1): a KS Φ: ℝ → ℝᵐ, q^KS = Φ(s); the embedding φ (6.2) writes it into
  the n-joint vector; a linearising KS (6.4) has y = f(φ(Φ(s))) = k·s.
* We store **offsets** Δq(s) = φ(Φ(s)) − q_init on a grid s_j = j Δs, j = −J … J (J = 40,
  Δs = 0.025: the thesis' 80 divisions of [−1, 1], 81 entries with s = 0) and interpolate
  linearly between entries, so that two synergies superpose (spec §2.3):
  q = q_init + Δq_x(s_x) + Δq_z(s_z).

**Construction** (Fig. 6.4, spec §2.3): for each entry j = 1 … J and each direction ±, starting
from the previous entry's posture, iterate

1. a Jacobian pseudo-inverse step of the KS joints on the stacked outputs
   [c(q) − c*; ω_torso(q)] (6 rows: the CoM position in the SP frame and the torso's rotation
   away from upright), c* the entry's target (k_a s_j along axis a, 0 along the other
   horizontal axis, the initial CoM height vertically);
2. ``closure_steps`` pseudo-inverse steps of the closing joints (the 6 right-leg joints in
   double support; none in single support) on the right foot's pose relative to the left
   [p_LR(q) − p_LR(q_init); ω_LR(q)] (6 rows), which puts the foot back where step 1 moved it;

until the CoM meets its target to ``tol`` and the torso and the right foot are restored
(``tol`` m in position, ``tol`` rad in rotation), or ``max_iter`` rounds.

Everything is expressed in the **left sole's frame** (the stance foot, the implicit base of the
thesis' Fig. 6.4): the kinematics run with the root at the origin, and every point and rotation
is mapped through the left sole's pose. The SP frame is the left sole's frame moved to the SP
centre (the midpoint of the support soles of the reference posture).

**Choices where the thesis is silent** (spec §5 item 10):

* The CoM block has all three rows ("two stacked 3 × m blocks"): the CoM height is held at its
  initial value. With the feet fixed and the torso upright the pelvis keeps 3 translational
  DoF, so the 6 × 12 system of step 1 is exactly determined up to the legs' redundancy.
* Rotation errors are the vector part ω(R) = ½ vee(R − Rᵀ) = sin θ · n of the relative rotation
  (zero exactly at R = I; smooth, unlike the rotation vector, at the identity).
* The pseudo-inverse is damped, J⁺ = Jᵀ(JJᵀ + λ²I)⁻¹ with λ = ``damping``; full steps; rows
  weighted equally (metres and radians).

**Kinematics**: MJX's ``kinematics`` on the model (so the JAX kinematics are MuJoCo's, checked
against ``mj_kinematics`` in the tests); the CoM is Σ m_b x_b / Σ m_b over the robot's bodies.
A :class:`RobotIndex` says where the robot's joints, bodies and soles are in the model; every
function takes the ``mjx.Model`` as an argument, so vmapping over models (link scaling) builds
one table per variant in one call.

References: G. Neumann, PhD thesis, TU Graz (2012), Ch. 6 (with Hauser, Neumann, Ijspeert,
Maass, "Biologically inspired kinematic synergies provide a new paradigm for balance control
of humanoid robots", Humanoids 2007); L. Sciavicco, B. Siciliano, Modelling and Control of
Robot Manipulators (pseudo-inverse kinematics).
"""

from __future__ import annotations

import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from mpjax import sim
from mpjax._checks import concrete
from mpjax._struct import config_dataclass, pytree_dataclass, static_field

AXES = ("x", "z")  # the thesis' names: x forward, z lateral (our model's y)


@config_dataclass
class RobotIndex:
    """Where the robot is in a model, and its kinematic tree (static, hashable; built from a
    ``mujoco.MjModel`` by :func:`robot_index`).

    Attributes:
      qpos: (n,) qpos address of each robot joint (the n-joint vector's order).
      bodies: the robot's body ids, parents first (the CoM sums over them).
      parents: each body's parent id (−1 for the root, whose free joint is held at the identity).
      body_joints: per body, its hinges as (joint id, position in the n-joint vector).
      torso: the body whose rotation is held upright.
      left_sole, right_sole: site ids of the sole centres (the feet's frames).
      sites, site_bodies: the two sole sites and their bodies.
      levels: the tree's depth levels below the root, each (body positions, their parents'
        positions (in ``bodies``), their hinge's joint id, the hinge's position in the n-joint
        vector (n: the body has no hinge)).
    """

    qpos: tuple[int, ...]
    bodies: tuple[int, ...]
    parents: tuple[int, ...]
    body_joints: tuple[tuple[tuple[int, int], ...], ...]
    torso: int
    left_sole: int
    right_sole: int
    sites: tuple[int, ...]
    site_bodies: tuple[int, ...]
    levels: tuple[tuple[tuple[int, ...], tuple[int, ...], tuple[int, ...], tuple[int, ...]], ...] = ()

    @property
    def n_joints(self) -> int:
        return len(self.qpos)


def robot_index(
    mj_model: Any, joints: tuple[str, ...], root: str, torso: str, left_sole: str, right_sole: str
) -> RobotIndex:
    """The :class:`RobotIndex` of the robot under body ``root`` of ``mj_model``.

    Args:
      joints: the names of the n robot joints, in the n-joint vector's order (hinges).
      root, torso: body names; ``left_sole``, ``right_sole``: site names.

    Raises:
      ValueError: an unknown name, a joint that is not a hinge or not under ``root``, or a hinge
        of the tree missing from ``joints``.
    """
    import mujoco

    def ident(kind: Any, name: str, what: str) -> int:
        i = mujoco.mj_name2id(mj_model, kind, name)
        if i < 0:
            raise ValueError(f"{what}={name!r} is not in the model")
        return int(i)

    root_id = ident(mujoco.mjtObj.mjOBJ_BODY, root, "root")
    jids = [ident(mujoco.mjtObj.mjOBJ_JOINT, j, "joint") for j in joints]
    bodies = []
    for b in range(mj_model.nbody):
        a = b
        while a > 0 and a != root_id:
            a = int(mj_model.body_parentid[a])
        if a == root_id:
            bodies.append(b)
    position = {j: i for i, j in enumerate(jids)}
    body_joints = []
    for b in bodies:
        hinges = []
        for jnt in range(int(mj_model.body_jntadr[b]), int(mj_model.body_jntadr[b] + mj_model.body_jntnum[b])):
            if b == root_id and mj_model.jnt_type[jnt] == mujoco.mjtJoint.mjJNT_FREE:
                continue
            if mj_model.jnt_type[jnt] != mujoco.mjtJoint.mjJNT_HINGE or jnt not in position:
                raise ValueError(
                    f"joint {mujoco.mj_id2name(mj_model, mujoco.mjtObj.mjOBJ_JOINT, jnt)!r} of the robot "
                    "is not one of the given hinge joints"
                )
            hinges.append((jnt, position[jnt]))
        if len(hinges) > 1:
            raise ValueError(
                f"body {mujoco.mj_id2name(mj_model, mujoco.mjtObj.mjOBJ_BODY, b)!r} has {len(hinges)} hinges; "
                "allowed is at most one per body"
            )
        body_joints.append(tuple(hinges))
    stray = [joints[i] for i, j in enumerate(jids) if int(mj_model.jnt_bodyid[j]) not in bodies]
    if stray:
        raise ValueError(f"joints {stray!r} are not under body {root!r}")
    sites = (
        ident(mujoco.mjtObj.mjOBJ_SITE, left_sole, "left_sole"),
        ident(mujoco.mjtObj.mjOBJ_SITE, right_sole, "right_sole"),
    )
    local = {b: i for i, b in enumerate(bodies)}
    depth = {root_id: 0}
    for b in bodies[1:]:
        depth[b] = depth[int(mj_model.body_parentid[b])] + 1
    levels = []
    for d in range(1, max(depth.values()) + 1):
        members = [b for b in bodies if depth[b] == d]
        hinge = [body_joints[local[b]][0] if body_joints[local[b]] else (0, len(joints)) for b in members]
        levels.append(
            (
                tuple(local[b] for b in members),
                tuple(local[int(mj_model.body_parentid[b])] for b in members),
                tuple(h[0] for h in hinge),
                tuple(h[1] for h in hinge),
            )
        )
    return RobotIndex(
        levels=tuple(levels),
        qpos=tuple(int(mj_model.jnt_qposadr[j]) for j in jids),
        bodies=tuple(bodies),
        parents=tuple(-1 if b == root_id else int(mj_model.body_parentid[b]) for b in bodies),
        body_joints=tuple(body_joints),
        torso=ident(mujoco.mjtObj.mjOBJ_BODY, torso, "torso"),
        left_sole=sites[0],
        right_sole=sites[1],
        sites=sites,
        site_bodies=tuple(int(mj_model.site_bodyid[s]) for s in sites),
    )


@config_dataclass
class SynergyConfig:
    """How a pair of synergies is built (module docstring).

    Attributes:
      robot: the :class:`RobotIndex`.
      joints: positions (in the n-joint vector) of the KS joints, optimised in step 1.
      closure: positions of the joints that restore the right foot in step 2.
      entries: J, table entries per direction (J = 40: Δs = 1/J = 0.025).
      tol: convergence tolerance, m and rad.
      max_iter: most rounds of steps 1 + 2 per entry.
      closure_steps: step-2 iterations per round.
      damping: λ of the damped pseudo-inverse.
      max_step: the largest joint change of one pseudo-inverse step (rad); longer steps are
        shortened (a far target is approached in several rounds instead of overshooting).
      hold_height: keep the CoM's vertical row in step 1 (hold the height) or drop it.
    """

    robot: RobotIndex
    joints: tuple[int, ...]
    closure: tuple[int, ...] = ()
    entries: int = 40
    tol: float = 1e-6
    max_iter: int = 60
    closure_steps: int = 2
    damping: float = 1e-4
    max_step: float = 0.05
    hold_height: bool = False

    def validate(self) -> None:
        n = self.robot.n_joints
        for name, idx in (("joints", self.joints), ("closure", self.closure)):
            bad = [i for i in idx if not (isinstance(i, int) and 0 <= i < n)]
            if bad or len(set(idx)) != len(idx):
                raise ValueError(f"{name}={idx!r}: allowed are distinct joint positions in [0, {n})")
        if not self.joints:
            raise ValueError("joints=(): a synergy needs at least one joint")
        if not (isinstance(self.entries, int) and self.entries >= 1):
            raise ValueError(f"entries={self.entries!r}: allowed is an integer ≥ 1")
        if not (self.tol > 0 and self.damping >= 0 and self.max_iter >= 1 and self.closure_steps >= 0):
            raise ValueError("tol > 0, damping ≥ 0, max_iter ≥ 1 and closure_steps ≥ 0 are required")

    @property
    def ds(self) -> float:
        return 1.0 / self.entries


@pytree_dataclass
class Support:
    """Which support a synergy pair is built for (traced, so that double and single support
    share one compiled build).

    Attributes:
      active: (m,) 1 at the ``config.joints`` that step 1 moves, 0 at those it holds.
      closing: () 1 runs step 2 (the right foot restored: double support), 0 skips it.
      single: () 1 puts the SP centre at the left sole, 0 midway between the soles.
      half_extent: (2,) (k_x, k_z) m, the SP's half extents forwards and sideways: s = ±1.
    """

    active: jax.Array
    closing: jax.Array
    single: jax.Array
    half_extent: jax.Array


def support(config: SynergyConfig, kind: str, half_extent: tuple[float, float], held: tuple[int, ...] = ()) -> Support:
    """The :class:`Support` of ``kind`` ``"double"`` (step 2 on) or ``"left"`` (SS-KS: the left
    sole is the SP, no step 2), with the ``config.joints`` in ``held`` not moved by step 1.

    Raises:
      ValueError: an unknown kind, half extents that are not two finite lengths > 0, or ``held``
        joints that are not KS joints.
    """
    if kind not in ("double", "left"):
        raise ValueError(f"kind={kind!r}: allowed are 'double', 'left'")
    if len(half_extent) != 2 or not all(math.isfinite(k) and k > 0 for k in half_extent):
        raise ValueError(f"half_extent={half_extent!r}: allowed are two finite lengths > 0 (m)")
    stray = [j for j in held if j not in config.joints]
    if stray:
        raise ValueError(f"held={stray!r} are not KS joints {config.joints!r}")
    active = np.asarray([0.0 if j in held else 1.0 for j in config.joints])
    return Support(
        active=jnp.asarray(active, jnp.float32),
        closing=jnp.asarray(1.0 if kind == "double" else 0.0, jnp.float32),
        single=jnp.asarray(0.0 if kind == "double" else 1.0, jnp.float32),
        half_extent=jnp.asarray(half_extent, jnp.float32),
    )


@pytree_dataclass
class Synergies:
    """Two synergies as look-up tables of joint offsets.

    Attributes:
      q_init: (n,) the posture at s = 0.
      table: (2, 2J + 1, n) Δq on the grid s_j = j/J, j = −J … J, for Φ_x (index 0) and Φ_z.
      origin: (3,) the SP centre in the left sole's frame; ``height`` () the held CoM height above it.
      residual: (2, 2J + 1) each entry's final error (max of the CoM, torso and closure errors).
      iterations: (2, 2J + 1) int32 rounds each entry took.
      entries: J (static).
    """

    q_init: jax.Array
    table: jax.Array
    origin: jax.Array
    height: jax.Array
    residual: jax.Array
    iterations: jax.Array
    entries: int = static_field()


# ---------------------------------------------------------------------------------------------
# Kinematics in the left sole's frame


def vee_skew(r: jax.Array) -> jax.Array:
    """ω(R) = ½ vee(R − Rᵀ) (module docstring)."""
    return 0.5 * jnp.stack([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])


def _quat_mat(quat: jax.Array) -> jax.Array:
    """(..., 3, 3) rotation matrices of unit quaternions (..., 4) (w, x, y, z)."""
    w, x, y, z = quat[..., 0], quat[..., 1], quat[..., 2], quat[..., 3]
    rows = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]
    return jnp.stack([jnp.stack(r, axis=-1) for r in rows], axis=-2)


def _axis_angle(axis: jax.Array, angle: jax.Array) -> jax.Array:
    """Rodrigues' formula: (..., 3, 3) rotations by ``angle`` (...,) about unit axes (..., 3)."""
    zero = jnp.zeros_like(angle)
    ax, ay, az = axis[..., 0], axis[..., 1], axis[..., 2]
    k = jnp.stack(
        [
            jnp.stack([zero, -az, ay], axis=-1),
            jnp.stack([az, zero, -ax], axis=-1),
            jnp.stack([-ay, ax, zero], axis=-1),
        ],
        axis=-2,
    )
    eye = jnp.broadcast_to(jnp.eye(3, dtype=k.dtype), k.shape)
    return eye + jnp.sin(angle)[..., None, None] * k + (1 - jnp.cos(angle))[..., None, None] * (k @ k)


def body_frames(model: sim.MjxModel, robot: RobotIndex, q: jax.Array) -> tuple[jax.Array, jax.Array]:
    """World positions (nb, 3) and rotations (nb, 3, 3) of the robot's bodies (``robot.bodies``
    order) at joint angles ``q`` (n,), the root at the origin: MuJoCo's forward kinematics
    (``mj_kinematics``) for a tree of hinges, one depth level of the tree at a time (a few
    large ops per level, so that its Jacobians compile and run fast on a CPU)."""
    dtype = q.dtype
    nb = len(robot.bodies)
    bodies = np.asarray(robot.bodies)
    pos = jnp.zeros((nb, 3), dtype)
    rot = jnp.broadcast_to(jnp.eye(3, dtype=dtype), (nb, 3, 3))
    q_ext = jnp.concatenate([q, jnp.zeros((1,), dtype)])  # index n: "no hinge", angle 0
    for level, parents, joint, qi in robot.levels:
        idx, par, jnt = np.asarray(level), np.asarray(parents), np.asarray(joint)
        b = bodies[idx]
        p = pos[par] + jnp.einsum("bij,bj->bi", rot[par], model.body_pos[b].astype(dtype))
        r = rot[par] @ _quat_mat(model.body_quat[b].astype(dtype))
        jpos = model.jnt_pos[jnt].astype(dtype) * (np.asarray(qi) < robot.n_joints)[:, None]
        anchor = p + jnp.einsum("bij,bj->bi", r, jpos)
        r = r @ _axis_angle(model.jnt_axis[jnt].astype(dtype), q_ext[np.asarray(qi)])
        p = anchor - jnp.einsum("bij,bj->bi", r, jpos)
        pos, rot = pos.at[idx].set(p), rot.at[idx].set(r)
    return pos, rot


def frames(model: sim.MjxModel, robot: RobotIndex, q: jax.Array) -> dict[str, jax.Array]:
    """The robot's CoM, torso rotation and right-sole pose in the left sole's frame, at joint
    angles ``q`` (n,) with the root at the origin (:func:`body_frames`).

    Returns:
      ``com`` (3,), ``torso`` (3, 3), ``right_pos`` (3,), ``right_rot`` (3, 3) in the left sole's
      frame, and the left sole's pose in the root's frame, ``left_pos`` (3,), ``left_rot`` (3, 3).
    """
    pos, rot = body_frames(model, robot, q)
    where = {b: i for i, b in enumerate(robot.bodies)}
    bodies = np.asarray(robot.bodies)
    mass = model.body_mass[bodies].astype(q.dtype)
    ipos = pos + jnp.einsum("bij,bj->bi", rot, model.body_ipos[bodies].astype(q.dtype))
    com = mass @ ipos / jnp.sum(mass)

    def site(sid: int) -> tuple[jax.Array, jax.Array]:
        i = where[int(robot.site_bodies[robot.sites.index(sid)])]
        return (
            pos[i] + rot[i] @ model.site_pos[sid].astype(q.dtype),
            rot[i] @ _quat_mat(model.site_quat[sid].astype(q.dtype)),
        )

    p_l, r_l = site(robot.left_sole)
    p_r, r_r = site(robot.right_sole)
    r_t = rot[where[robot.torso]]
    return {
        "com": r_l.T @ (com - p_l),
        "torso": r_l.T @ r_t,
        "right_pos": r_l.T @ (p_r - p_l),
        "right_rot": r_l.T @ r_r,
        "left_pos": p_l,
        "left_rot": r_l,
    }


def support_origin(model: sim.MjxModel, robot: RobotIndex, q: jax.Array, single: jax.Array | float = 0.0) -> jax.Array:
    """(3,) the SP centre in the left sole's frame: midway to the right sole, or (``single`` = 1)
    the left sole."""
    return (1.0 - jnp.asarray(single, q.dtype)) * 0.5 * frames(model, robot, q)["right_pos"]


def pcom(model: sim.MjxModel, robot: RobotIndex, q: jax.Array, origin: jax.Array) -> jax.Array:
    """(2,) the projected CoM (x forward, z lateral) relative to the SP centre ``origin`` (3,)."""
    return (frames(model, robot, q)["com"] - origin)[:2]


def damped_pinv_step(jac: jax.Array, err: jax.Array, damping: float, max_step: float = math.inf) -> jax.Array:
    """Δ = Jᵀ (J Jᵀ + λ² I)⁻¹ e for J (r, m), e (r,): the damped least-norm step, scaled down
    to ``max_step`` in its largest entry."""
    gram = jac @ jac.T + (damping**2) * jnp.eye(jac.shape[0], dtype=jac.dtype)
    step = jac.T @ jnp.linalg.solve(gram, err)
    return step * jnp.minimum(1.0, max_step / jnp.maximum(jnp.max(jnp.abs(step)), 1e-12))


# ---------------------------------------------------------------------------------------------
# Construction


def _restore(model, config: SynergyConfig, sup: Support, q, target, refs):
    """Rounds of steps 1 and 2 from ``q`` until the CoM is at ``target`` (3,) (module docstring).
    Returns ``(q, residual, rounds)``. Each round evaluates the kinematics three times (the two
    Jacobians with their values, and the error), which keeps the compiled loop small."""
    robot = config.robot
    origin, torso_ref, pos_ref, rot_ref = refs
    joints, closure = np.asarray(config.joints), np.asarray(config.closure, np.int64)
    rows = np.array([0, 1, 2, 3, 4, 5] if config.hold_height else [0, 1, 3, 4, 5])
    goal = jnp.concatenate([target, jnp.zeros((3,), q.dtype)])[rows]

    def outputs(q):  # [CoM − origin; ω_torso] rows, and the closure error (6,), from one pass
        f = frames(model, robot, q)
        upper = jnp.concatenate([f["com"] - origin, vee_skew(f["torso"] @ torso_ref.T)])[rows]
        close = jnp.concatenate([f["right_pos"] - pos_ref, vee_skew(f["right_rot"] @ rot_ref.T)])
        return upper, close

    def with_value(fn):
        return jax.jacfwd(lambda q: (fn(q), fn(q)), has_aux=True)

    active = sup.active.astype(q.dtype)
    closing = sup.closing.astype(q.dtype)

    def error(q):
        upper, close = outputs(q)
        e = jnp.max(jnp.abs(upper - goal))
        return jnp.maximum(e, closing * jnp.max(jnp.abs(close))) if config.closure else e

    def closure_step(_, q):
        jac_c, value = with_value(lambda q: outputs(q)[1])(q)
        step = damped_pinv_step(jac_c[:, closure], -value, config.damping, config.max_step)
        return q.at[closure].add(closing * step)

    def round_(carry):
        q, _, it = carry
        jac, value = with_value(lambda q: outputs(q)[0])(q)  # step 1: the stacked CoM + torso rows
        step = damped_pinv_step(jac[:, joints] * active[None, :], goal - value, config.damping, config.max_step)
        q = q.at[joints].add(active * step)  # held joints have zero columns: their step is 0
        if config.closure and config.closure_steps:  # step 2: the right foot back
            q = jax.lax.fori_loop(0, config.closure_steps, closure_step, q)
        return q, error(q), it + 1

    def more(carry):
        _, err, it = carry
        return (err > config.tol) & (it < config.max_iter)

    q, err, it = jax.lax.while_loop(more, round_, (q, error(q), jnp.zeros((), jnp.int32)))
    return q, err, it


def _references(model, config: SynergyConfig, sup: Support, q_ref):
    f = frames(model, config.robot, q_ref)
    origin = support_origin(model, config.robot, q_ref, sup.single)
    upright = jnp.eye(3, dtype=q_ref.dtype)  # the torso aligned with the stance sole
    return origin, upright, f["right_pos"], f["right_rot"], f["com"] - origin


def balance_posture(
    model: sim.MjxModel, config: SynergyConfig, sup: Support, q_nominal: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """q_init: ``q_nominal`` (n,) moved by steps 1 + 2 until the pCoM is at the SP centre with the
    torso upright and the right foot where it is in ``q_nominal``. Returns ``(q_init, residual)``."""
    origin, torso_ref, pos_ref, rot_ref, com = _references(model, config, sup, q_nominal)
    target = jnp.stack([0.0, 0.0, com[2]]).astype(q_nominal.dtype)
    q, err, _ = _restore(model, config, sup, q_nominal, target, (origin, torso_ref, pos_ref, rot_ref))
    return q, err


def build(model: sim.MjxModel, config: SynergyConfig, sup: Support, q_init: jax.Array) -> Synergies:
    """Both synergies Φ_x, Φ_z from ``q_init`` (n,) (module docstring): one ``scan`` over the J
    entries of each of the four half-tables (axis × direction, vmapped), a ``while_loop``
    of steps 1 + 2 inside. Jit it with ``config`` static; ``sup`` (:class:`Support`) is traced, so
    double- and single-support tables share one program; vmap it over models for variants."""
    config.validate()
    origin, torso_ref, pos_ref, rot_ref, com = _references(model, config, sup, q_init)
    refs = (origin, torso_ref, pos_ref, rot_ref)
    height = com[2]
    k = sup.half_extent.astype(q_init.dtype)

    def half_table(axis: jax.Array, direction: jax.Array):
        def entry(q, j):
            s = direction * j * config.ds
            target = jnp.zeros((3,), q_init.dtype).at[axis].set(k[axis] * s).at[2].set(height)
            q, err, it = _restore(model, config, sup, q, target, refs)
            return q, (q - q_init, err, it)

        _, out = jax.lax.scan(entry, q_init, jnp.arange(1, config.entries + 1, dtype=q_init.dtype))
        return out

    axes = jnp.asarray([0, 0, 1, 1])
    dirs = jnp.asarray([1.0, -1.0, 1.0, -1.0], q_init.dtype)
    dq, err, it = jax.vmap(half_table)(axes, dirs)  # (4, J, n), (4, J), (4, J)
    zero = jnp.zeros((1, q_init.shape[0]), q_init.dtype)

    def assemble(pos, neg, z):
        return jnp.concatenate([neg[::-1], z, pos], axis=0)

    table = jnp.stack([assemble(dq[0], dq[1], zero), assemble(dq[2], dq[3], zero)])
    zero_e = jnp.zeros((1,), err.dtype)
    residual = jnp.stack([assemble(err[0], err[1], zero_e), assemble(err[2], err[3], zero_e)])
    zero_i = jnp.zeros((1,), it.dtype)
    iterations = jnp.stack([assemble(it[0], it[1], zero_i), assemble(it[2], it[3], zero_i)])
    return Synergies(
        q_init=q_init,
        table=table,
        origin=origin,
        height=height,
        residual=residual,
        iterations=iterations,
        entries=config.entries,
    )


# ---------------------------------------------------------------------------------------------
# Use


def grid(entries: int = 40) -> np.ndarray:
    """(2J + 1,) the table's s values j/J, j = −J … J."""
    return np.arange(-entries, entries + 1) / entries


def offset(syn: Synergies, axis: int, s: jax.Array, *, clip: bool = False) -> jax.Array:
    """Δq_a(s) (n,): linear interpolation of synergy ``axis`` (0 = Φ_x, 1 = Φ_z) at ``s`` ().

    Raises:
      ValueError: a concrete ``s`` outside [−1, 1] without ``clip=True``. (Traced values are
        held at the table's ends, as ``clip`` does: inside jit there is no value to check.)
    """
    if axis not in (0, 1):
        raise ValueError(f"axis={axis!r}: allowed are 0 (Φ_x) and 1 (Φ_z)")
    value = concrete(s)
    if value is not None and not clip and (not np.all(np.isfinite(value)) or np.any(np.abs(value) > 1.0)):
        raise ValueError(f"s={value!r} is outside the synergy's range [-1, 1]; pass clip=True to hold it at the border")
    j = syn.entries
    u = (jnp.clip(s, -1.0, 1.0) + 1.0) * j  # in [0, 2J]
    lo = jnp.clip(jnp.floor(u), 0, 2 * j - 1).astype(jnp.int32)
    w = u - lo
    table = syn.table[axis]
    return (1 - w) * table[lo] + w * table[lo + 1]


def posture(syn: Synergies, s_x: jax.Array, s_z: jax.Array, *, clip: bool = False) -> jax.Array:
    """q = q_init + Δq_x(s_x) + Δq_z(s_z) (n,): the superposition of spec §2.3."""
    return syn.q_init + offset(syn, 0, s_x, clip=clip) + offset(syn, 1, s_z, clip=clip)


def superposition_error(
    model: sim.MjxModel, robot: RobotIndex, syn: Synergies, s_x: jax.Array, s_z: jax.Array
) -> jax.Array:
    """‖pCoM(q_init + Δq_x + Δq_z) − (pCoM_x(q_init + Δq_x), pCoM_z(q_init + Δq_z))‖ (m) at
    one (s_x, s_z) (Fig. 6.8)."""
    both = pcom(model, robot, posture(syn, s_x, s_z), syn.origin)
    only_x = pcom(model, robot, syn.q_init + offset(syn, 0, s_x), syn.origin)
    only_z = pcom(model, robot, syn.q_init + offset(syn, 1, s_z), syn.origin)
    return jnp.linalg.norm(both - jnp.stack([only_x[0], only_z[1]]))


def table_outputs(model: sim.MjxModel, robot: RobotIndex, syn: Synergies) -> dict[str, jax.Array]:
    """Each entry's outputs (Fig. 6.6): ``pcom`` (2, 2J + 1, 2), the torso's rotation error
    ``torso`` (2, 2J + 1) rad and the right foot's displacement from its initial pose
    ``foot_pos`` (m) / ``foot_rot`` (rad), (2, 2J + 1) each."""
    f0 = frames(model, robot, syn.q_init)

    def one(dq):
        f = frames(model, robot, syn.q_init + dq)
        return {
            "pcom": (f["com"] - syn.origin)[:2],
            "torso": jnp.arcsin(jnp.clip(jnp.linalg.norm(vee_skew(f["torso"])), 0.0, 1.0)),
            "foot_pos": jnp.linalg.norm(f["right_pos"] - f0["right_pos"]),
            "foot_rot": jnp.arcsin(jnp.clip(jnp.linalg.norm(vee_skew(f["right_rot"] @ f0["right_rot"].T)), 0.0, 1.0)),
        }

    return jax.vmap(jax.vmap(one))(syn.table)


def as_dict(syn: Synergies) -> dict[str, Any]:
    """The tables as plain lists (for results files)."""
    return {"q_init": np.asarray(syn.q_init).tolist(), "table": np.asarray(syn.table).tolist(), "entries": syn.entries}
