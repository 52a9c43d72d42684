"""MJCF scenes of the grasping-in-clutter task: a floating Barrett-like hand, a table, one of
three objects and random static clutter, written for MuJoCo MJX.

Kroemer, Detry, Piater, Peters (2010), "Combining active learning and reactive control for
robot grasping", Robotics and Autonomous Systems 58(9), Sec. 4.2; spec
``grasping_cgb_reactive.md`` §5.2 and §8.4 items 17, 18 and 20 (the proposals for a
simulated hand, objects and clutter, which this module follows where the paper is silent).

Notation and frames. World z is up; the table top is the plane z = 0; the target object's
nominal pose puts its frame above the world origin with yaw 0. The hand frame h has its
origin at the palm's centre; the fingers open towards −z_h, so the approach direction is
a = −z_h (in the world, a = −R[:, 2] of the hand's rotation R). Finger 3 sits on the +x_h side
of the palm, fingers 1 and 2 on the −x_h side at y_h = +0.025 m and −0.025 m: with the spread
at 0 they close towards +x_h, opposite finger 3 (the "two fingers opposite one" grasp). All
lengths are metres, masses kilograms, angles radians, forces newtons, torques N·m.

:func:`make_scene` returns a :class:`GraspScene`: the XML, the compiled ``mujoco.MjModel`` (load
MJX with ``mpjax.sim.put_model``), a :class:`SceneIds` of the indices later code needs (qpos
and dof addresses, actuators, geoms, bodies; static ints, so jitted code reads contacts and
poses without name look-ups) and the clutter it drew. :func:`scene_xml` gives the XML alone.

**Hand** (§8.4 item 17; the paper's robot is a PA-10 arm with a Barrett BH8 hand).

* Base: one body with 3 slide joints (world x, y, z) then 3 hinges (z, y, x, each about the
  axis as already turned by the ones before: R = Rz(yaw) Ry(pitch) Rx(roll), singular at
  pitch = ±π/2, where x_h is vertical). The slides' ``ref`` is the start pose, so their qpos
  *is* the palm centre's world position and qpos0 is the start pose: palm centre at
  ``HAND_START`` = (0, 0, 0.35), palm facing down (R = I). Each of the 6 joints has a
  position actuator, so the controller commands a base pose (ctrl = [x, y, z, yaw, pitch,
  roll]): slides kp = 2000 N/m, hinges kp = 50 N·m/rad; the damping is joint damping
  (integrated implicitly by the Euler step in MuJoCo C and MJX alike), near critical:
  84 N·s/m on the slides (2·√(kp·m), m = 0.88 kg the hand's mass) and 1.6 N·m·s/rad on the
  hinges (armature 0.01 kg·m², standing in for the arm's wrist inertia; damping ratio
  0.98–1.09 over the finger postures). Every hand body
  has gravity compensation (``gravcomp="1"``), so the hand holds its pose without a steady
  offset and a held object sags it by m_obj·g/kp ≤ 1.3 mm. Control ranges: x, y ∈ ±0.4,
  z ∈ [0, 0.6], yaw ∈ ±2π, pitch ∈ ±π/2, roll ∈ ±π; the base joints themselves are unlimited.
* Palm: box 0.085 × 0.085 × 0.04, 0.6 kg (its collision shape: see "The palm's collision shape").
* Fingers (BH8-280-like): each a knuckle (flex) joint on the palm face (z_h = −0.02) at
  x_h = +0.04 (finger 3) or −0.04 (fingers 1 and 2, at spread 0), a proximal capsule of
  length 0.07 (radius 0.0095, 0.05 kg) and a distal capsule of length 0.056 (radius 0.0085,
  0.03 kg) mounted with a fixed bend of 42° = 0.733 towards the palm (as the BH8's distal
  link is). Flex 0 is the BH8's zero, the finger stretched out
  in the palm plane; positive flex turns it towards the approach direction and on under
  the palm (range 0–2.4: 0–137.5°). The distal joint follows the proximal at
  q_dist = q_prox / 3 (the BH8's 1/3 coupling: proximal 0–140°, distal 0–48°) through a joint
  equality constraint (MJX supports ``<equality><joint>`` with its polynomial; a fixed
  tendon would only let an actuator drive a sum, not enforce the ratio), solref 0.005 s
  (MuJoCo's floor is 2 steps = 0.004 s). The fingertips meet on the hand's axis at about
  flex 1.4, 0.10 below the palm face; at flex 0.5 the tips are 0.22 apart.
* Spread: fingers 1 and 2 each turn about a palm-normal axis at (−0.025, ±0.025) (their flex
  joints sit 0.015 further out), in opposite senses, by the shared spread angle ∈ [0, π]:
  0 = both opposite finger 3, π/2 = facing each other, π = beside finger 3 (the BH8's
  range). The second spread joint is tied to the first by a joint equality (ratio 1); one
  actuator drives the pair. Knuckle bodies 0.02 kg.
* Finger actuators: position servos on the three proximal flex joints and on spread joint 1,
  kp = 5 N·m/rad, torque limited to ±1.5 N·m (≈ 12 N at the fingertip: the BH8's 15 N
  class, and the "stall" of closing at equal rate); joint armature 0.002 kg·m² (the
  motor's reflected inertia; 0.0005 on the distal joints), damping 0.2 N·m·s/rad (damping
  ratio 0.9–1.0 with kp, the armature and the links).

**Objects** (§8.4 item 18; each a free body of compound primitives, masses split over its
geoms, inertia from the geoms' shapes; frame at the main part's centre).

* ``"box"``: wooden box 0.10 × 0.07 × 0.05, 0.25 kg, lying on its 0.10 × 0.07 face.
* ``"can"``: toy watering can: cylinder body r 0.05, h 0.10 (0.11 kg); top handle arched
  along x from (−0.035, 0) to (+0.035, 0) on the lid, 0.05 high (a half ellipse through 5
  points: 4 capsules of radius 0.006, 0.025 kg together); spout capsule r 0.008 from
  (0.04, 0, −0.025) to (0.12, 0, 0.045) in the body frame (0.015 kg); total 0.15 kg.
* ``"paddle"``: table-tennis paddle lying flat: blade cylinder r 0.075, 0.012 thick
  (0.065 kg), handle capsule r 0.013 along +x from 0.07 to 0.17 (0.025 kg); total 0.09 kg. It
  rests on a static 3 cm riser under its centre of mass (which lies 0.033 from the blade's
  centre towards the handle): two rails, capsules of radius 0.015 along x (0.04 long between
  the caps' centres) at y = ±0.02, standing on the table. The rim overhangs the rails by
  4 cm at the sides (±y) and 7 cm opposite the handle, where fingers reach under it (on the
  handle's side the rails end 7 mm inside the rim), and the handle hangs free. The paper does not say
  how its paddle lay (spec §8.4 item 18 flags it); a riser is the choice that keeps both the
  rim and the handle graspable, and rails (rather than a block) keep its contact a
  capsule–box one, on which MJX and MuJoCo C agree to rounding (below).

**Clutter** (§8.4 item 18): 6 static slots (world geoms, no joints: "static" costs no degrees
of freedom and no object–clutter dynamics), alternately box and cylinder, of which
``n_clutter`` (3–6, or drawn uniformly from 3–6 by the seed when ``None``) are placed and
the rest parked 10 m below the table, where they never touch anything. The model's structure
(geoms, pairs, their types) is therefore the same for every seed and count of one object, so
the ``mjx.Model``s of several cluttered scenes stack for ``vmap``. ``n_clutter=0`` gives a
clean scene without the slots (another, smaller structure: no cylinder pairs for the box).
From ``numpy.random.default_rng(seed)`` (the same draws for every object, so seed k is a
comparable layout around each): which slots are used, sizes (box half-sides
U[0.02, 0.04] in x and y, cylinder radius U[0.02, 0.04], half-heights U[0.03, 0.07]), yaw
U[0, π), a direction U[0, 2π) from the object and a gap U[0.05, 0.15]: the horizontal
distance between the item's footprint and the object's footprint (both computed
exactly, from the shapes' 2-D outlines), solved for along that direction. Items keep at
least 0.01 from each other (bounding circles) and are redrawn until they do.

**Contacts** (MJX-friendly, §8.4 item 17). Every geom has contype = conaffinity = 0; only the
explicit ``<contact><pair>`` list collides:

* fingers and palm vs object: condim 4, friction 1.0 sliding, 0.01 (m) torsional;
* fingers and palm vs clutter, table (and the paddle's riser): condim 3, friction 0.8;
* object vs table (and the paddle vs its riser): condim 3, friction 0.8.

Object–clutter contacts are not modelled (the clutter lies ≥ 5 cm from the object, and MJX
could not collide a box with the can's body), nor are hand–hand contacts (at spread 0 the
fingers close in planes 2.5 cm apart and pass each other at deep flex; at other spreads
deeply flexed fingers may pass through each other).

The palm's collision shape. MJX (mujoco 4.2.0, ``impl="jax"``) has no collision function for
(cylinder, box): its ``put_model`` raises ``NotImplementedError``. Its box–box collider exists
but makes MJX's step compile much longer (a batch of 64 cluttered box scenes, float32, XLA's
default optimisation, 2 CPU cores: 64 s against 47 s with the raft below, which runs 8 %
slower: 74 against 68 ms a step) and puts the contact point on a face where MuJoCo C puts it
halfway between the surfaces. So the palm box (its mass, its look) meets
only the table plane; against everything else (object, clutter, riser) the palm is a raft of
3 capsules of radius 0.02 along y_h at x_h = −0.0225, 0, 0.0225, inscribed in the box
(massless, invisible): the same outer extent, but rounded. Its flat underside is 3 lines
0.045 long (a 4.5 × 4.5 cm support square, 3.5 mm dips between the lines), and it misses the
box's long edges by up to 8 mm and its corners by 15 mm. The blade (a cylinder) touches the
riser's rails through a massless box 0.12 × 0.08 inscribed in the blade (same height and
thickness): the rails' contact lines lie inside it, so while the blade rests on the riser this
is the blade's contact exactly.

How closely MJX follows MuJoCo C depends on the pair (measured in float64 on scripted grasps
of 200 steps = 0.4 s). Capsule–box, plane–box and plane–capsule agree to rounding: a grasp and
lift of the box, max |Δqpos| 2e-11 (in the box's tilt while it rests on 4 table contacts;
the hand's coordinates 3e-13), with or without clutter; the paddle resting on its rails,
2e-11. Capsule–capsule (fingers on the can's handle or the paddle's handle) places the
contact 3e-6 apart in the two engines, so a pinch of the paddle's handle diverges from the
first contact (1e-6) to 1e-2 as the handle slips out. Pairs with a cylinder
(capsule–cylinder: fingers and raft against the can's body, the blade and cylinder clutter)
are found by a signed-distance descent in MJX and by the convex collider in MuJoCo C: a grasp
of the can's body diverges to 2e-2 within 0.3 s of contact (both lift it 3.8 cm).

**Options.** Timestep 2 ms (§8.4 item 17). Euler integrator (semi-implicit: joint damping is
implicit in MuJoCo C and MJX alike). ``implicitfast`` would also treat the actuators'
velocity terms implicitly, but MJX's version keeps them for force-clamped actuators, which
MuJoCo C does not (a clamped position servo drifts apart by 0.24 rad in 0.2 s), so with the
fingers' torque limits the two engines would integrate different equations; the gains above
are well inside Euler's stability limit at 2 ms (ω·dt ≤ 0.14; the limit is 2). Pyramidal
friction cones and the Newton solver with MuJoCo's defaults (elliptic cones make MJX's step
compile about 1.5× longer).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from mpjax import sim
from mpjax._struct import config_dataclass
from tasks.mjcf import element as _el

OBJECTS = ("box", "can", "paddle")

# -- options ---------------------------------------------------------------------------------
TIMESTEP = 0.002
# -- hand ------------------------------------------------------------------------------------
HAND_START = (0.0, 0.0, 0.35)
PALM_HALF = (0.0425, 0.0425, 0.02)
PALM_MASS = 0.6
RAFT_RADIUS = 0.02
RAFT_X = (-0.0225, 0.0, 0.0225)
RAFT_HALF_LENGTH = PALM_HALF[1] - RAFT_RADIUS
KNUCKLE_RADIUS = 0.04  # palm centre → flex axis, in the palm plane
SPREAD_PIVOT = (-0.025, 0.025)  # (x, |y|) of fingers 1 and 2's spread axes
SPREAD_TO_FLEX = KNUCKLE_RADIUS + SPREAD_PIVOT[0]  # 0.015
KNUCKLE_MASS = 0.02
PROX_LENGTH, PROX_RADIUS, PROX_MASS = 0.07, 0.0095, 0.05
DIST_LENGTH, DIST_RADIUS, DIST_MASS = 0.056, 0.0085, 0.03
DIST_BEND = math.radians(42.0)
FLEX_RANGE = (0.0, 2.4)
DIST_RATIO = 1.0 / 3.0
SPREAD_RANGE = (0.0, math.pi)
HAND_MASS = PALM_MASS + 2 * KNUCKLE_MASS + 3 * (PROX_MASS + DIST_MASS)  # 0.88
SLIDE_KP = 2000.0
SLIDE_DAMPING = 2.0 * math.sqrt(SLIDE_KP * HAND_MASS)  # ≈ 84: critical
HINGE_KP, HINGE_DAMPING, HINGE_ARMATURE = 50.0, 1.6, 0.01
FINGER_KP, FINGER_DAMPING, FINGER_ARMATURE, FINGER_TORQUE = 5.0, 0.2, 0.002, 1.5
DIST_ARMATURE, DIST_DAMPING = 0.0005, 0.02
EQUALITY_SOLREF = (0.005, 1.0)
BASE_CTRL = (
    (-0.4, 0.4),
    (-0.4, 0.4),
    (0.0, 0.6),
    (-2 * math.pi, 2 * math.pi),
    (-math.pi / 2, math.pi / 2),
    (-math.pi, math.pi),
)
BASE_JOINTS = ("hand_x", "hand_y", "hand_z", "hand_yaw", "hand_pitch", "hand_roll")
# -- contacts --------------------------------------------------------------------------------
GRASP_FRICTION = (1.0, 1.0, 0.01, 0.0001, 0.0001)
ENV_FRICTION = (0.8, 0.8, 0.01, 0.0001, 0.0001)
# -- objects ---------------------------------------------------------------------------------
BOX_HALF, BOX_MASS = (0.05, 0.035, 0.025), 0.25
CAN_RADIUS, CAN_HALF_HEIGHT, CAN_BODY_MASS = 0.05, 0.05, 0.11
CAN_HANDLE_HALF_SPAN, CAN_HANDLE_HEIGHT, CAN_HANDLE_RADIUS, CAN_HANDLE_MASS, CAN_HANDLE_SEGMENTS = (
    0.035,
    0.05,
    0.006,
    0.025,
    4,
)
CAN_SPOUT = ((0.04, 0.0, -0.025), (0.12, 0.0, 0.045))
CAN_SPOUT_RADIUS, CAN_SPOUT_MASS = 0.008, 0.015
BLADE_RADIUS, BLADE_HALF_THICK, BLADE_MASS = 0.075, 0.006, 0.065
HANDLE_FROM_X, HANDLE_TO_X, HANDLE_RADIUS, HANDLE_MASS = 0.07, 0.17, 0.013, 0.025
BLADE_SOLE_HALF = (0.06, 0.04)  # box inscribed in the blade: 0.06² + 0.04² < 0.075²
RISER_RADIUS, RISER_HALF_LENGTH, RISER_Y = 0.015, 0.02, (0.02, -0.02)  # two rails: tops at z = 0.03
# -- clutter ---------------------------------------------------------------------------------
CLUTTER_SLOTS = ("box", "cylinder", "box", "cylinder", "box", "cylinder")
CLUTTER_COUNTS = (3, 6)  # the spec's range (§8.4 item 18); 0 is also allowed (no clutter)
CLUTTER_GAP = (0.05, 0.15)
CLUTTER_HALF_SIDE = (0.02, 0.04)
CLUTTER_RADIUS = (0.02, 0.04)
CLUTTER_HALF_HEIGHT = (0.03, 0.07)
CLUTTER_SEPARATION = 0.01
CLUTTER_PARKED_Z = -10.0
TABLE_HALF = 0.5

_RGBA = {
    "hand": "0.35 0.35 0.38 1",
    "finger": "0.55 0.55 0.6 1",
    "box": "0.72 0.52 0.3 1",
    "can": "0.2 0.55 0.3 1",
    "paddle": "0.75 0.15 0.12 1",
    "handle": "0.8 0.65 0.45 1",
    "table": "0.85 0.82 0.75 1",
    "table_body": "0.55 0.45 0.35 1",
    "riser": "0.4 0.4 0.45 1",
    "clutter": "0.3 0.45 0.75 1",
}


@config_dataclass
class ClutterItem:
    """One placed clutter item (world frame; the object's nominal pose is the origin).

    Attributes:
      slot: clutter slot 0..5 (its geom is ``SceneIds.clutter_geoms[slot]``).
      kind: ``"box"`` or ``"cylinder"``.
      pos: (3,) centre (x, y, z); it stands on the table, z = half-height.
      size: MuJoCo geom size: (hx, hy, hz) for a box, (radius, half-height) for a cylinder.
      yaw: rotation about z.
      gap: horizontal distance between its footprint and the object's footprint.
    """

    slot: int
    kind: str
    pos: tuple[float, float, float]
    size: tuple[float, ...]
    yaw: float
    gap: float


@config_dataclass
class SceneIds:
    """Indices into the model of a grasp scene (static Python ints and tuples of them).

    Attributes:
      hand_body: the hand's body.
      hand_qpos, hand_dof, hand_actuators: (6,) the base joints x, y, z, yaw, pitch, roll.
      flex_qpos, flex_dof, flex_actuators: (3,) proximal flex joints of fingers 1, 2, 3.
      distal_qpos: (3,) the coupled distal joints of fingers 1, 2, 3.
      spread_qpos: (2,) the spread joints of fingers 1 and 2; ``spread_actuator`` drives both.
      object_body: the object's body; ``object_qpos`` / ``object_dof`` the first address of
        its free joint (7 qpos: position, quaternion w x y z; 6 dofs).
      object_geoms: the object's collision geoms (without the paddle's sole, which touches
        only the riser).
      palm_geoms: the palm box (it collides with the table only), then the 3 raft capsules
        (the palm against everything else).
      finger_geoms: (6,) proximal and distal capsule of fingers 1, 2, 3 (in that order).
      fingertip_geoms: (3,) the distal capsules of fingers 1, 2, 3.
      tip_sites: (3,) sites at the fingertips (the distal capsules' end centres);
        ``palm_site`` the palm's centre (the hand frame's origin).
      hand_geoms: palm_geoms + finger_geoms.
      clutter_geoms: (6,) every clutter slot (() in a clean scene); ``clutter_active`` says
        which are placed.
      table_geom: the table plane; ``riser_geoms`` the paddle's riser (its 2 rails; () for the
        other objects).
    """

    hand_body: int
    hand_qpos: tuple[int, ...]
    hand_dof: tuple[int, ...]
    hand_actuators: tuple[int, ...]
    flex_qpos: tuple[int, ...]
    flex_dof: tuple[int, ...]
    flex_actuators: tuple[int, ...]
    distal_qpos: tuple[int, ...]
    spread_qpos: tuple[int, ...]
    spread_actuator: int
    object_body: int
    object_qpos: int
    object_dof: int
    object_geoms: tuple[int, ...]
    palm_geoms: tuple[int, ...]
    finger_geoms: tuple[int, ...]
    fingertip_geoms: tuple[int, ...]
    tip_sites: tuple[int, ...]
    palm_site: int
    hand_geoms: tuple[int, ...]
    clutter_geoms: tuple[int, ...]
    clutter_active: tuple[bool, ...]
    table_geom: int
    riser_geoms: tuple[int, ...]


@dataclasses.dataclass(frozen=True, eq=False)
class GraspScene:
    """A generated scene: ``xml``, the compiled ``mj_model``, its ``ids``, the ``object`` name,
    the ``seed`` and the placed ``clutter``."""

    xml: str
    mj_model: Any
    ids: SceneIds
    object: str
    seed: int
    clutter: tuple[ClutterItem, ...]

    @property
    def home_ctrl(self) -> np.ndarray:
        """(nu,) the controls that hold the start pose: the base at ``HAND_START`` with R = I,
        fingers stretched (flex 0), spread 0 (the model's keyframe ``home``)."""
        return np.asarray(self.mj_model.key_ctrl[0], float).copy()


# ---------------------------------------------------------------------------------------------
# Validation


def _check_object(name: Any) -> str:
    if not isinstance(name, str) or name not in OBJECTS:
        raise ValueError(f"object={name!r}: allowed objects are {', '.join(map(repr, OBJECTS))}")
    return name


def _check_clutter(seed: Any, n_clutter: Any) -> None:
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"seed={seed!r} must be a non-negative integer")
    if n_clutter is None:
        return
    lo, hi = CLUTTER_COUNTS
    ok = not isinstance(n_clutter, bool) and isinstance(n_clutter, int | np.integer)
    if not ok or not (n_clutter == 0 or lo <= n_clutter <= hi):
        allowed = f"an integer {lo}..{hi}, 0 (no clutter) or None (drawn from {lo}..{hi} by the seed)"
        raise ValueError(f"n_clutter={n_clutter!r}: allowed are {allowed}")


# ---------------------------------------------------------------------------------------------
# Footprints (2-D, world xy at the object's nominal pose) and clutter placement


def _seg_dist(p: np.ndarray, a: Sequence[float], b: Sequence[float]) -> np.ndarray:
    """Distance (N,) from points p (N, 2) to the segment a–b."""
    a2, b2 = np.asarray(a[:2], float), np.asarray(b[:2], float)
    ab = b2 - a2
    t = np.clip(((p - a2) @ ab) / (ab @ ab), 0.0, 1.0)
    return np.linalg.norm(p - (a2 + t[:, None] * ab), axis=-1)


def _rect_sdf(p: np.ndarray, half: Sequence[float]) -> np.ndarray:
    q = np.abs(p) - np.asarray(half[:2], float)
    return np.linalg.norm(np.maximum(q, 0.0), axis=-1) + np.minimum(q.max(axis=-1), 0.0)


def object_footprint_distance(name: str, points: np.ndarray) -> np.ndarray:
    """Signed horizontal distance (N,) from world points (N, 2) to the object's footprint
    (negative inside), at the object's nominal pose."""
    _check_object(name)
    p = np.asarray(points, float).reshape(-1, 2)
    if name == "box":
        return _rect_sdf(p, BOX_HALF)
    if name == "can":
        body = np.linalg.norm(p, axis=-1) - CAN_RADIUS
        spout = _seg_dist(p, *CAN_SPOUT) - CAN_SPOUT_RADIUS
        return np.minimum(body, spout)
    blade = np.linalg.norm(p, axis=-1) - BLADE_RADIUS
    handle = _seg_dist(p, (HANDLE_FROM_X, 0.0), (HANDLE_TO_X, 0.0)) - HANDLE_RADIUS
    return np.minimum(blade, handle)


def clutter_outline(
    kind: str, size: Sequence[float], center: Sequence[float], yaw: float, spacing: float = 0.001
) -> np.ndarray:
    """Points (N, 2) on the footprint outline of a clutter item, ≤ ``spacing`` apart."""
    if kind == "cylinder":
        n = max(16, math.ceil(2 * math.pi * size[0] / spacing))
        phi = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
        local = size[0] * np.stack([np.cos(phi), np.sin(phi)], axis=-1)
    else:
        hx, hy = size[0], size[1]
        corners = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy], [hx, hy]])
        parts = []
        for a, b in itertools.pairwise(corners):
            n = max(2, math.ceil(np.linalg.norm(b - a) / spacing))
            t = np.linspace(0.0, 1.0, n, endpoint=False)[:, None]
            parts.append(a + t * (b - a))
        local = np.concatenate(parts)
    c, s = math.cos(yaw), math.sin(yaw)
    return local @ np.array([[c, s], [-s, c]]) + np.asarray(center[:2], float)


def _gap(name: str, kind: str, size: Sequence[float], center: Sequence[float], yaw: float) -> float:
    return float(object_footprint_distance(name, clutter_outline(kind, size, center, yaw)).min())


def _draw_clutter(name: str, seed: int, n_clutter: int | None) -> tuple[ClutterItem, ...]:
    rng = np.random.default_rng(seed)
    lo, hi = CLUTTER_COUNTS
    n = int(rng.integers(lo, hi + 1)) if n_clutter is None else int(n_clutter)
    slots = sorted(int(i) for i in rng.choice(len(CLUTTER_SLOTS), size=n, replace=False))
    items: list[ClutterItem] = []
    for slot in slots:
        kind = CLUTTER_SLOTS[slot]
        for _ in range(1000):
            hz = float(rng.uniform(*CLUTTER_HALF_HEIGHT))
            if kind == "box":
                size: tuple[float, ...] = (
                    float(rng.uniform(*CLUTTER_HALF_SIDE)),
                    float(rng.uniform(*CLUTTER_HALF_SIDE)),
                    hz,
                )
                bound = math.hypot(size[0], size[1])
            else:
                size = (float(rng.uniform(*CLUTTER_RADIUS)), hz)
                bound = size[0]
            yaw = float(rng.uniform(0.0, math.pi))
            phi = float(rng.uniform(0.0, 2 * math.pi))
            gap = float(rng.uniform(*CLUTTER_GAP))
            direction = np.array([math.cos(phi), math.sin(phi)])
            # bisection along the ray: the gap grows with the distance once clear of the object
            near, far = 0.0, 1.0
            for _ in range(50):
                mid = 0.5 * (near + far)
                if _gap(name, kind, size, mid * direction, yaw) < gap:
                    near = mid
                else:
                    far = mid
            center = far * direction
            if (
                any(math.dist(center, it.pos[:2]) < bound + _bound(it) + CLUTTER_SEPARATION for it in items)
                or max(abs(center[0]), abs(center[1])) + bound > TABLE_HALF - 0.05
            ):
                continue
            achieved = _gap(name, kind, size, center, yaw)
            items.append(ClutterItem(slot, kind, (float(center[0]), float(center[1]), hz), size, yaw, achieved))
            break
        else:  # pragma: no cover - the annulus has room for 6 items by a wide margin
            raise RuntimeError(f"could not place clutter slot {slot} for object={name!r}, seed={seed}")
    return tuple(items)


def _bound(item: ClutterItem) -> float:
    return math.hypot(item.size[0], item.size[1]) if item.kind == "box" else item.size[0]


# ---------------------------------------------------------------------------------------------
# MJCF


def _quat_z(yaw: float) -> tuple[float, ...]:
    return (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))


def _finger(i: int) -> str:
    """Finger i (1, 2, 3): its bodies, in the hand body's frame. The finger frame has +x
    pointing outwards in the palm plane and z = z_h; the flex axis is its +y, so a positive
    flex turns the link from +x towards −z (the approach direction)."""
    rgba = _RGBA["finger"]
    distal = _el(
        "body",
        [
            _el("joint", name=f"f{i}_dist", type="hinge", axis="0 1 0", armature=DIST_ARMATURE, damping=DIST_DAMPING),
            _el(
                "geom",
                name=f"f{i}_dist",
                type="capsule",
                fromto=(0, 0, 0, DIST_LENGTH, 0, 0),
                size=DIST_RADIUS,
                mass=DIST_MASS,
                rgba=rgba,
            ),
            _el("site", name=f"f{i}_tip", pos=(DIST_LENGTH, 0, 0), size=0.004),
        ],
        name=f"f{i}_dist",
        pos=(PROX_LENGTH, 0, 0),
        quat=(math.cos(DIST_BEND / 2), 0, math.sin(DIST_BEND / 2), 0),  # the fixed bend towards the palm
        gravcomp=1,
    )
    flex = _el(
        "joint",
        name=f"f{i}_flex",
        type="hinge",
        axis="0 1 0",
        range=FLEX_RANGE,
        armature=FINGER_ARMATURE,
        damping=FINGER_DAMPING,
    )
    prox_geom = _el(
        "geom",
        name=f"f{i}_prox",
        type="capsule",
        fromto=(0, 0, 0, PROX_LENGTH, 0, 0),
        size=PROX_RADIUS,
        mass=PROX_MASS,
        rgba=rgba,
    )
    face = -PALM_HALF[2]
    if i == 3:  # fixed, on the +x side: the finger frame is the hand frame
        return _el("body", [flex, prox_geom, distal], name="f3_prox", pos=(KNUCKLE_RADIUS, 0, face), gravcomp=1)
    # fingers 1 (+y) and 2 (−y): finger frame = hand frame turned by π about z (outwards = −x_h);
    # finger 1 spreads about −z_h, finger 2 about +z_h, so both turn towards each other
    prox = _el("body", [flex, prox_geom, distal], name=f"f{i}_prox", pos=(SPREAD_TO_FLEX, 0, 0), gravcomp=1)
    spread = _el(
        "joint",
        name=f"f{i}_spread",
        type="hinge",
        axis="0 0 -1" if i == 1 else "0 0 1",
        range=SPREAD_RANGE,
        armature=FINGER_ARMATURE,
        damping=FINGER_DAMPING,
    )
    knuckle = _el("geom", name=f"f{i}_knuckle", type="sphere", size=0.011, mass=KNUCKLE_MASS, rgba=_RGBA["hand"])
    y = SPREAD_PIVOT[1] if i == 1 else -SPREAD_PIVOT[1]
    return _el(
        "body",
        [spread, knuckle, prox],
        name=f"f{i}_knuckle",
        pos=(SPREAD_PIVOT[0], y, face),
        quat="0 0 0 1",
        gravcomp=1,
    )


def _hand() -> str:
    joints = [
        _el("joint", name=name, type="slide", axis=axis, ref=ref, damping=SLIDE_DAMPING)
        for name, axis, ref in zip(BASE_JOINTS[:3], ("1 0 0", "0 1 0", "0 0 1"), HAND_START, strict=True)
    ]
    joints += [
        _el("joint", name=name, type="hinge", axis=axis, damping=HINGE_DAMPING, armature=HINGE_ARMATURE)
        for name, axis in zip(BASE_JOINTS[3:], ("0 0 1", "0 1 0", "1 0 0"), strict=True)
    ]
    palm = [_el("geom", name="palm", type="box", size=PALM_HALF, mass=PALM_MASS, rgba=_RGBA["hand"])]
    palm += [
        _el(
            "geom",
            name=f"palm_raft{k}",
            type="capsule",
            fromto=(x, -RAFT_HALF_LENGTH, 0, x, RAFT_HALF_LENGTH, 0),
            size=RAFT_RADIUS,
            mass=0,
            group=3,
            rgba="0 0 0 0",
        )
        for k, x in enumerate(RAFT_X)
    ]
    palm.append(_el("site", name="palm_centre", size=0.005))
    return _el("body", [*joints, *palm, *(_finger(i) for i in (1, 2, 3))], name="hand", pos=HAND_START, gravcomp=1)


def _can_handle_points() -> list[tuple[float, float, float]]:
    phis = np.linspace(0.0, math.pi, CAN_HANDLE_SEGMENTS + 1)
    return [(-CAN_HANDLE_HALF_SPAN * math.cos(p), 0.0, CAN_HALF_HEIGHT + CAN_HANDLE_HEIGHT * math.sin(p)) for p in phis]


def _object(name: str) -> tuple[str, list[tuple[str, str]]]:
    """The object's body XML and its collision geoms as (name, type)."""
    if name == "box":
        z = BOX_HALF[2]
        geoms = [("object_box", "box", {"size": BOX_HALF, "mass": BOX_MASS, "rgba": _RGBA["box"]})]
    elif name == "can":
        z = CAN_HALF_HEIGHT
        can = _RGBA["can"]
        geoms = [
            ("object_body", "cylinder", {"size": (CAN_RADIUS, CAN_HALF_HEIGHT), "mass": CAN_BODY_MASS, "rgba": can})
        ]
        geoms += [
            (
                f"object_handle{k}",
                "capsule",
                {
                    "fromto": (*a, *b),
                    "size": CAN_HANDLE_RADIUS,
                    "mass": CAN_HANDLE_MASS / CAN_HANDLE_SEGMENTS,
                    "rgba": can,
                },
            )
            for k, (a, b) in enumerate(itertools.pairwise(_can_handle_points()))
        ]
        geoms.append(
            (
                "object_spout",
                "capsule",
                {
                    "fromto": (*CAN_SPOUT[0], *CAN_SPOUT[1]),
                    "size": CAN_SPOUT_RADIUS,
                    "mass": CAN_SPOUT_MASS,
                    "rgba": can,
                },
            )
        )
    else:
        z = 2 * RISER_RADIUS + BLADE_HALF_THICK
        geoms = [
            (
                "object_blade",
                "cylinder",
                {"size": (BLADE_RADIUS, BLADE_HALF_THICK), "mass": BLADE_MASS, "rgba": _RGBA["paddle"]},
            ),
            (
                "object_handle",
                "capsule",
                {
                    "fromto": (HANDLE_FROM_X, 0, 0, HANDLE_TO_X, 0, 0),
                    "size": HANDLE_RADIUS,
                    "mass": HANDLE_MASS,
                    "rgba": _RGBA["handle"],
                },
            ),
        ]
    children = ['<freejoint name="object"/>\n', *(_el("geom", name=g, type=t, **a) for g, t, a in geoms)]
    if name == "paddle":  # the blade's contact with the riser's rails (see the module docstring)
        children.append(
            _el(
                "geom",
                name="object_sole",
                type="box",
                size=(*BLADE_SOLE_HALF, BLADE_HALF_THICK),
                mass=0,
                group=3,
                rgba="0 0 0 0",
            )
        )
    return _el("body", children, name="object", pos=(0, 0, z)), [(g, t) for g, t, _ in geoms]


def paddle_com_x() -> float:
    """x of the paddle's centre of mass in its frame (blade centre), where the riser sits."""
    return HANDLE_MASS * 0.5 * (HANDLE_FROM_X + HANDLE_TO_X) / (BLADE_MASS + HANDLE_MASS)


def _pair(g1: str, g2: str, condim: int, friction: Sequence[float]) -> str:
    return _el("pair", geom1=g1, geom2=g2, condim=str(condim), friction=friction)


def scene_xml(object: str, *, seed: int = 0, n_clutter: int | None = None) -> tuple[str, tuple[ClutterItem, ...]]:
    """The MJCF text of a scene and the clutter placed in it.

    Args:
      object: ``"box"``, ``"can"`` or ``"paddle"``.
      seed: seed of the clutter (``numpy.random.default_rng``); the same seed gives the same
        scene.
      n_clutter: how many of the 6 clutter slots to place: 3..6; ``None`` draws it uniformly
        from 3..6 with the seed; 0 gives a clean scene without clutter slots.

    Raises:
      ValueError: unknown object, bad seed or bad clutter count (the message names the
        argument, its value and what is allowed).
    """
    name = _check_object(object)
    _check_clutter(seed, n_clutter)
    clutter = _draw_clutter(name, int(seed), n_clutter) if n_clutter != 0 else ()
    placed = {it.slot: it for it in clutter}
    obj_body, obj_geoms = _object(name)

    half = TABLE_HALF
    world = [
        _el("light", name="top", pos="0 0 1.5", dir="0 0 -1", diffuse="0.8 0.8 0.8"),
        _el("geom", name="table", type="plane", size=(half, half, 0.01), rgba=_RGBA["table"]),
        _el(
            "geom",
            name="table_body",
            type="box",
            pos=(0, 0, -0.0205),
            size=(half, half, 0.02),
            rgba=_RGBA["table_body"],
        ),
    ]
    if name == "paddle":
        x0, x1 = paddle_com_x() - RISER_HALF_LENGTH, paddle_com_x() + RISER_HALF_LENGTH
        world += [
            _el(
                "geom",
                name=f"riser{k}",
                type="capsule",
                fromto=(x0, y, RISER_RADIUS, x1, y, RISER_RADIUS),
                size=RISER_RADIUS,
                rgba=_RGBA["riser"],
            )
            for k, y in enumerate(RISER_Y)
        ]
    slots = CLUTTER_SLOTS if n_clutter != 0 else ()
    for slot, kind in enumerate(slots):
        item = placed.get(slot)
        if item is None:  # parked: far below the table, never touching anything
            size: tuple[float, ...] = (0.03, 0.03, 0.05) if kind == "box" else (0.03, 0.05)
            pos, yaw = (2.0 * slot, 0.0, CLUTTER_PARKED_Z), 0.0
        else:
            size, pos, yaw = item.size, item.pos, item.yaw
        world.append(
            _el("geom", name=f"clutter{slot}", type=kind, pos=pos, quat=_quat_z(yaw), size=size, rgba=_RGBA["clutter"])
        )

    # the explicit contact pairs: nothing else collides (every geom has contype = conaffinity = 0)
    fingers = [f"f{i}_{part}" for i in (1, 2, 3) for part in ("prox", "dist")]
    hand = fingers + [f"palm_raft{k}" for k in range(len(RAFT_X))]  # the palm box meets only the table
    pairs: list[str] = []
    for g, _ in obj_geoms:
        pairs += [_pair(h, g, 4, GRASP_FRICTION) for h in hand]
    for slot in range(len(slots)):
        pairs += [_pair(h, f"clutter{slot}", 3, ENV_FRICTION) for h in hand]
    pairs += [_pair(h, "table", 3, ENV_FRICTION) for h in [*fingers, "palm"]]
    pairs += [_pair(g, "table", 3, ENV_FRICTION) for g, _ in obj_geoms]
    if name == "paddle":
        for k in range(len(RISER_Y)):
            pairs += [_pair(h, f"riser{k}", 3, ENV_FRICTION) for h in [*hand, "object_sole"]]

    actuators = [
        _el("position", name=j, joint=j, kp=SLIDE_KP if k < 3 else HINGE_KP, ctrlrange=BASE_CTRL[k])
        for k, j in enumerate(BASE_JOINTS)
    ]
    limit = (-FINGER_TORQUE, FINGER_TORQUE)
    actuators += [
        _el("position", name=f"f{i}", joint=f"f{i}_flex", kp=FINGER_KP, ctrlrange=FLEX_RANGE, forcerange=limit)
        for i in (1, 2, 3)
    ]
    actuators.append(
        _el("position", name="spread", joint="f1_spread", kp=FINGER_KP, ctrlrange=SPREAD_RANGE, forcerange=limit)
    )
    equalities = [
        _el(
            "joint",
            name=f"f{i}_coupling",
            joint1=f"f{i}_dist",
            joint2=f"f{i}_flex",
            polycoef=(0, DIST_RATIO, 0, 0, 0),
            solref=EQUALITY_SOLREF,
        )
        for i in (1, 2, 3)
    ]
    equalities.append(
        _el(
            "joint",
            name="spread_coupling",
            joint1="f2_spread",
            joint2="f1_spread",
            polycoef=(0, 1, 0, 0, 0),
            solref=EQUALITY_SOLREF,
        )
    )
    home_ctrl = (*HAND_START, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    note = f"<!-- tasks/grasp_scene.py: object={name}, seed={int(seed)}, n_clutter={n_clutter}; do not edit. -->\n"
    body = [
        note,
        _el("compiler", angle="radian", autolimits="true"),
        _el("option", timestep=TIMESTEP, gravity=(0, 0, -9.81), integrator="Euler"),
        _el("default", [_el("geom", contype="0", conaffinity="0")]),
        _el("visual", [_el("global", offwidth="640", offheight="480")]),
        _el("worldbody", [*world, _hand(), obj_body]),
        _el("contact", pairs),
        _el("equality", equalities),
        _el("actuator", actuators),
        _el("keyframe", [_el("key", name="home", ctrl=home_ctrl)]),
    ]
    return _el("mujoco", body, model=f"grasp-{name}"), clutter


def make_scene(object: str, *, seed: int = 0, n_clutter: int | None = None) -> GraspScene:
    """Generate, compile and index a grasp scene (arguments as :func:`scene_xml`).

    Returns:
      a :class:`GraspScene`; ``sim.put_model(scene.mj_model)`` is its ``mjx.Model``.
    """
    import mujoco

    xml, clutter = scene_xml(object, seed=seed, n_clutter=n_clutter)
    m = sim.load_mjcf(xml)

    def obj_id(kind: Any, name: str) -> int:
        i = mujoco.mj_name2id(m, kind, name)
        if i < 0:  # pragma: no cover - the generator wrote every name looked up here
            raise KeyError(name)
        return int(i)

    def joint(name: str) -> int:
        return obj_id(mujoco.mjtObj.mjOBJ_JOINT, name)

    def geom(name: str) -> int:
        return obj_id(mujoco.mjtObj.mjOBJ_GEOM, name)

    def act(name: str) -> int:
        return obj_id(mujoco.mjtObj.mjOBJ_ACTUATOR, name)

    obj_body = obj_id(mujoco.mjtObj.mjOBJ_BODY, "object")
    obj_joint = joint("object")
    object_geoms = tuple(
        g
        for g in range(int(m.body_geomadr[obj_body]), int(m.body_geomadr[obj_body] + m.body_geomnum[obj_body]))
        if mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) != "object_sole"
    )
    palm = (geom("palm"), *(geom(f"palm_raft{k}") for k in range(len(RAFT_X))))
    finger_geoms = tuple(geom(f"f{i}_{part}") for i in (1, 2, 3) for part in ("prox", "dist"))
    placed = {it.slot for it in clutter}
    n_slots = 0 if n_clutter == 0 else len(CLUTTER_SLOTS)
    ids = SceneIds(
        hand_body=obj_id(mujoco.mjtObj.mjOBJ_BODY, "hand"),
        hand_qpos=tuple(int(m.jnt_qposadr[joint(j)]) for j in BASE_JOINTS),
        hand_dof=tuple(int(m.jnt_dofadr[joint(j)]) for j in BASE_JOINTS),
        hand_actuators=tuple(act(j) for j in BASE_JOINTS),
        flex_qpos=tuple(int(m.jnt_qposadr[joint(f"f{i}_flex")]) for i in (1, 2, 3)),
        flex_dof=tuple(int(m.jnt_dofadr[joint(f"f{i}_flex")]) for i in (1, 2, 3)),
        flex_actuators=tuple(act(f"f{i}") for i in (1, 2, 3)),
        distal_qpos=tuple(int(m.jnt_qposadr[joint(f"f{i}_dist")]) for i in (1, 2, 3)),
        spread_qpos=tuple(int(m.jnt_qposadr[joint(f"f{i}_spread")]) for i in (1, 2)),
        spread_actuator=act("spread"),
        object_body=obj_body,
        object_qpos=int(m.jnt_qposadr[obj_joint]),
        object_dof=int(m.jnt_dofadr[obj_joint]),
        object_geoms=object_geoms,
        palm_geoms=palm,
        finger_geoms=finger_geoms,
        fingertip_geoms=finger_geoms[1::2],
        tip_sites=tuple(obj_id(mujoco.mjtObj.mjOBJ_SITE, f"f{i}_tip") for i in (1, 2, 3)),
        palm_site=obj_id(mujoco.mjtObj.mjOBJ_SITE, "palm_centre"),
        hand_geoms=palm + finger_geoms,
        clutter_geoms=tuple(geom(f"clutter{k}") for k in range(n_slots)),
        clutter_active=tuple(k in placed for k in range(n_slots)),
        table_geom=geom("table"),
        riser_geoms=tuple(geom(f"riser{k}") for k in range(len(RISER_Y))) if object == "paddle" else (),
    )
    return GraspScene(xml=xml, mj_model=m, ids=ids, object=object, seed=int(seed), clutter=clutter)
