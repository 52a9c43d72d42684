r"""A HOAP-2-like 25-DoF humanoid on a tilting platform, as MJCF (thesis Ch. 6 stand-in robot).

Thesis Ch. 6 ran its kinematic synergies on Fujitsu's HOAP-2 in Webots; the thesis gives none of
the robot's data. The model here is built from the stand-in numbers of spec
``thesis_part2_dmp_synergies.md`` §2.11 (the public Webots PROTO: masses, hip anchors, leg chain
and joint ranges, 0.1 m thigh and shank, the 0.095 × 0.065 m foot, 9 N·m motors) and the thesis'
support polygon (9.5 cm × 14.3 cm in double support, spec §2.2).

**Frame.** MuJoCo's z-up frame: x forward, y left, z up. The thesis' Webots frame is y-up with z
lateral (pointing to the robot's right: right-handed, y up, x forward); its pCoM_z is our −y.
Sign choice (spec §5 item 9): our s_z > 0 moves the CoM to the robot's **left** (+y), so the
thesis' s_z is minus ours; s_x > 0 forwards (+x) in both. Pitch joints turn about +y (a positive hip pitch
swings the thigh backwards, a positive knee flexes it), roll joints about +x, yaw about +z.

**Bodies** (root first): ``torso`` (free joint; 2.376 kg, CoM (−0.03, 0.00028, 0.0672)),
``waist`` (the lower trunk, 0.498 kg, on ``body_joint_1``, waist pitch), two 6-joint legs hanging
from the hip anchors (−0.034, ±0.039, −0.055) in the chain order of the PROTO (hip yaw, pitch,
roll, knee, ankle pitch, ankle roll), two 5-joint arms from the shoulders (−0.034, ±0.0995, 0.09)
(shoulder pitch, roll, elbow yaw, elbow pitch, wrist yaw; upper arm 0.101 m, forearm 0.1 m) and a
2-joint head. Joint names are the PROTO's (``lleg_joint_3`` is the left hip pitch).

**What the spec leaves open, chosen here:**

* The arm and head link masses: the 1.76 kg that the stated 7.16 kg total leaves after torso,
  waist and legs, split 0.73 kg per arm (shoulder 0.06, upper arm 0.24, elbow 0.05, forearm
  0.25, hand 0.13) and 0.30 kg for the head (neck 0.05, head 0.25). Link CoMs sit at the middle
  of each link; inertias are those of a thin rod (m L²/12 across, m r²/2 along with r = 2 cm),
  with a 10⁻⁵ kg·m² floor.
* The ankle axis lies 0.04 m above the sole (the 0.039 m foot box plus the touch plate), and the
  foot box is centred under the ankle.
* **Pressure sensors**: four contact spheres (radius 4 mm) per sole at the box's corners
  (±0.0475, ±0.0325) from the foot centre, each with a ``touch`` sensor on a site around it. The
  spheres are the feet's only collision geoms, so the convex hull of the eight sensor points is
  the support polygon itself: 9.5 cm × 14.3 cm in double support, and s = ±1 of the synergies
  are its borders (spec §2.3). The measured CoP is the force-weighted mean of the sensor points
  (:func:`observation`); ``framepos`` sensors give the sensor points in the platform's frame
  and the pelvis' (the hips' midpoint on the waist) height and up axis, so the observation is
  a function of ``sensordata`` alone,
  the same in MuJoCo C and MJX.
* **Servos**: position actuators kp = 60 N·m/rad with the PROTO's 9 N·m torque limit, joint
  damping 2 N·m·s/rad and armature 0.005 kg·m² (the thesis' servos are "local PD position
  controllers" with unknown gains; these hold the 7 kg robot with the knees bent with about
  1° of sag, and the damping makes the whole-body sway on the ankles' compliance (≈ 2 Hz)
  decay in a few periods instead of ringing). Joint ranges are the PROTO's, as the actuators' control range;
  the joints themselves are not limited (a fall ends the episode before any limit matters).
  Two ranges are widened: hip roll to ±0.541 (the PROTO: [−0.367, 0.541]) and ankle roll to
  ±0.52 (±0.436): Φ_z needs −0.49 and 0.46 rad at s_z = ±1 to put the CoM on the SP's side
  borders (Fig. 6.6 shows the thesis' robot reaching them), which the PROTO's adduction limit
  would cut at s_z ≈ 0.75.
* **Platform**: a 0.6 m square plate (a box 2 cm thick; MuJoCo allows planes only on static
  bodies) whose top face is the support plane, on two
  hinges about x (Θ_x, the thesis' rotation about its x axis, which tilts the robot sideways)
  and y, at the plate's top centre; both hinges are position servos (kp 4000 N·m/rad,
  damping 150, 10 kg plate), so the experiment drives the platform by its control inputs.
  It is the surfboard of E1 and the floor of every other experiment (held at 0).
* **Wind**: a force on the torso body's CoM (``xfrc_applied``), E1's W₁/W₂.
* **Load**: each hand carries a ``load`` body (a sphere) of mass ``load`` kg (E3a's "heavy
  weight": 0.25 kg per hand there, 1 mg otherwise).
* Physics: 2 ms step, Euler with implicit joint damping, pyramidal friction μ = 1,
  Newton solver; the robot's only contacts are the eight sole spheres against the platform.

**Link-length scaling** (E3a): :func:`scale_fields` multiplies every body, geom and site
position and size of the robot (the feet and so the support polygon included; the platform
excluded) by the factor and the inertias by its square; the masses are kept. It returns the
``MjModel`` fields, so that MuJoCo C (:func:`scaled_model`) and MJX (``sim.randomize``) get
the same numbers.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from mpjax import sim
from tasks.mjcf import element as _el

TIMESTEP = 0.002
CONTROL_SKIP = 4  # 8 ms control step (thesis §6.4)
FOOT_LENGTH = 0.095
FOOT_WIDTH = 0.065
FOOT_HEIGHT = 0.039
ANKLE_HEIGHT = 0.04  # ankle axis above the sole
HIP_ANCHOR = (-0.034, 0.039, -0.055)
THIGH = 0.1
SHANK = 0.1
SHOULDER = (-0.034, 0.0995, 0.09)
UPPER_ARM = 0.101
FOREARM = 0.1
SENSOR_RADIUS = 0.004
SERVO_KP = 300.0
SERVO_TORQUE = 9.0
SERVO_LAG = 0.3  # s: the servos' command filter (module docstring: the one calibrated constant)
JOINT_DAMPING = 3.0
ARMATURE = 0.01
PLATFORM_KP = 4000.0
PLATFORM_DAMPING = 150.0
PLATFORM_RANGE = 0.35
SP_HALF = (FOOT_LENGTH / 2, HIP_ANCHOR[1] + FOOT_WIDTH / 2)  # (0.0475, 0.0715) m: 9.5 × 14.3 cm

# (name, role, axis, range) of the left leg in chain order (spec §2.11); the right leg mirrors
# it with the yaw and roll ranges negated and swapped.
LEG_CHAIN = (
    ("joint_1", "hip yaw", "z", (-0.541, 1.588)),
    ("joint_3", "hip pitch", "y", (-1.431, 1.239)),
    ("joint_2", "hip roll", "x", (-0.541, 0.541)),
    ("joint_4", "knee", "y", (-0.0175, 2.269)),
    ("joint_5", "ankle pitch", "y", (-1.065, 1.065)),
    ("joint_6", "ankle roll", "x", (-0.52, 0.52)),
)
LEG_MASSES = (0.0394, 0.4385, 0.1727, 0.2858, 0.1711, 0.1368 + 0.02)
ARM_CHAIN = (
    ("joint_1", "shoulder pitch", "y", (-1.57, 1.57), 0.06),
    ("joint_2", "shoulder roll", "x", (-0.1, 1.65), 0.24),
    ("joint_3", "elbow yaw", "z", (-1.57, 1.57), 0.05),
    ("joint_4", "elbow pitch", "y", (-1.9, 0.0), 0.25),
    ("joint_5", "wrist yaw", "z", (-1.57, 1.57), 0.13),
)
HEAD_CHAIN = (("head_joint_1", "z", (-1.0, 1.0), 0.05), ("head_joint_2", "y", (-0.5, 0.5), 0.25))
BODY_RANGE = (-0.017453, 1.5708)

LEFT_LEG = tuple(f"lleg_{j[0]}" for j in LEG_CHAIN)
RIGHT_LEG = tuple(f"rleg_{j[0]}" for j in LEG_CHAIN)
LEGS = LEFT_LEG + RIGHT_LEG
JOINTS = (
    "body_joint_1",
    *LEFT_LEG,
    *RIGHT_LEG,
    *(f"larm_{j[0]}" for j in ARM_CHAIN),
    *(f"rarm_{j[0]}" for j in ARM_CHAIN),
    *(h[0] for h in HEAD_CHAIN),
)
PLATFORM_JOINTS = ("platform_x", "platform_y")
SENSORS = tuple(f"{side}_{corner}" for side in ("lfoot", "rfoot") for corner in ("fl", "fr", "bl", "br"))

_AXES = {"x": (1, 0, 0), "y": (0, 1, 0), "z": (0, 0, 1)}
_RGBA = {"robot": "0.75 0.78 0.82 1", "dark": "0.25 0.27 0.3 1", "plate": "0.55 0.45 0.35 1", "load": "0.8 0.2 0.2 1"}


def _rod_inertia(mass: float, length: float, axis: str = "z", radius: float = 0.02) -> tuple[float, float, float]:
    across = max(mass * length**2 / 12 + mass * radius**2 / 4, 1e-5)
    along = max(mass * radius**2 / 2, 1e-5)
    return tuple(along if a == axis else across for a in "xyz")  # type: ignore[return-value]


def _inertial(mass: float, pos: Sequence[float], diag: Sequence[float]) -> str:
    return _el("inertial", mass=mass, pos=pos, diaginertia=diag)


def _joint(name: str, axis: str) -> str:
    return _el("joint", name=name, type="hinge", axis=_AXES[axis])


def _leg(side: str) -> str:
    """The leg of ``side`` ("l" or "r") as nested bodies, in the waist's frame."""
    sign = 1.0 if side == "l" else -1.0
    # Link geometry: (body position in the parent, child CoM, visual capsule end points).
    frames = {
        "joint_1": ((HIP_ANCHOR[0], sign * HIP_ANCHOR[1], HIP_ANCHOR[2]), (0, 0, 0), 0.0),
        "joint_3": ((0, 0, 0), (0, 0, -THIGH / 2), THIGH),
        "joint_2": ((0, 0, 0), (0, 0, -0.005), 0.0),
        "joint_4": ((0, 0, -THIGH), (0, 0, -SHANK / 2), SHANK),
        "joint_5": ((0, 0, -SHANK), (0, 0, 0), 0.0),
        "joint_6": ((0, 0, 0), (0, 0, FOOT_HEIGHT / 2 - ANKLE_HEIGHT), 0.0),
    }
    inner = ""
    for (suffix, _role, axis, _rng), mass in reversed(list(zip(LEG_CHAIN, LEG_MASSES, strict=True))):
        pos, com, length = frames[suffix]
        children = [_joint(f"{side}leg_{suffix}", axis)]
        if suffix == "joint_6":  # the foot: box visual, four sensor spheres, the sole site
            box_z = FOOT_HEIGHT / 2 - ANKLE_HEIGHT
            children.append(_inertial(mass, com, (1e-4, 1.5e-4, 2e-4)))
            children.append(
                _el(
                    "geom",
                    name=f"{side}foot",
                    type="box",
                    size=(FOOT_LENGTH / 2, FOOT_WIDTH / 2, FOOT_HEIGHT / 2),
                    pos=(0, 0, box_z),
                    rgba=_RGBA["dark"],
                )
            )
            for corner, (cx, cy) in {"fl": (1, 1), "fr": (1, -1), "bl": (-1, 1), "br": (-1, -1)}.items():
                p = (cx * FOOT_LENGTH / 2, cy * FOOT_WIDTH / 2, SENSOR_RADIUS - ANKLE_HEIGHT)
                children.append(
                    _el(
                        "geom",
                        name=f"{side}foot_{corner}",
                        type="sphere",
                        size=SENSOR_RADIUS,
                        pos=p,
                        contype=1,
                        conaffinity=0,
                        condim=3,
                        friction=(1.0, 0.005, 0.0001),
                        rgba=_RGBA["dark"],
                    )
                )
                children.append(_el("site", name=f"{side}foot_{corner}", type="sphere", size=2 * SENSOR_RADIUS, pos=p))
            children.append(_el("site", name=f"{side}sole", pos=(0, 0, -ANKLE_HEIGHT), size=0.003))
        else:
            children.append(_inertial(mass, com, _rod_inertia(mass, max(length, 0.02))))
            if length:
                children.append(
                    _el("geom", type="capsule", fromto=(0, 0, 0, 0, 0, -length), size=0.018, rgba=_RGBA["robot"])
                )
        if inner:
            children.append(inner)
        inner = _el("body", children, name=f"{side}leg_{suffix}_link", pos=pos)
    return inner


def _arm(side: str, load: float) -> str:
    sign = 1.0 if side == "l" else -1.0
    frames = {
        "joint_1": ((SHOULDER[0], sign * SHOULDER[1], SHOULDER[2]), (0, 0, 0), 0.0),
        "joint_2": ((0, 0, 0), (0, 0, -UPPER_ARM / 2), UPPER_ARM),
        "joint_3": ((0, 0, -UPPER_ARM), (0, 0, 0), 0.0),
        "joint_4": ((0, 0, 0), (0, 0, -FOREARM / 2), FOREARM),
        "joint_5": ((0, 0, -FOREARM), (0, 0, -0.02), 0.0),
    }
    inner = _el(
        "body",
        [_el("geom", name=f"{side}load", type="sphere", size=0.02, mass=load, rgba=_RGBA["load"])],
        name=f"{side}hand_load",
        pos=(0, 0, -0.04),
    )
    for suffix, _role, axis, _rng, mass in reversed(ARM_CHAIN):
        pos, com, length = frames[suffix]
        children = [_joint(f"{side}arm_{suffix}", axis), _inertial(mass, com, _rod_inertia(mass, max(length, 0.02)))]
        if length:
            children.append(
                _el("geom", type="capsule", fromto=(0, 0, 0, 0, 0, -length), size=0.015, rgba=_RGBA["robot"])
            )
        children.append(inner)
        inner = _el("body", children, name=f"{side}arm_{suffix}_link", pos=pos)
    return inner


def _head() -> str:
    (n1, a1, _r1, m1), (n2, a2, _r2, m2) = HEAD_CHAIN
    head = _el(
        "body",
        [
            _joint(n2, a2),
            _inertial(m2, (0, 0, 0.05), (4e-4, 4e-4, 4e-4)),
            _el("geom", type="sphere", size=0.045, pos=(0, 0, 0.05), rgba=_RGBA["robot"]),
        ],
        name="head_link",
        pos=(0, 0, 0.02),
    )
    return _el(
        "body",
        [_joint(n1, a1), _inertial(m1, (0, 0, 0.01), (1e-5, 1e-5, 1e-5)), head],
        name="neck_link",
        pos=(-0.03, 0, 0.15),
    )


def xml(load: float = 1e-6) -> str:
    """The MJCF text of the robot on its platform (module docstring); ``load`` kg per hand."""
    if not (isinstance(load, float | int) and math.isfinite(load) and load > 0):
        raise ValueError(f"load={load!r}: allowed is a finite mass > 0 kg")
    waist = _el(
        "body",
        [
            _joint("body_joint_1", "y"),
            _inertial(0.49768, (-0.03, 0, -0.03), (6e-4, 4e-4, 6e-4)),
            _el("geom", type="box", size=(0.04, 0.06, 0.025), pos=(-0.03, 0, -0.035), rgba=_RGBA["robot"]),
            _el("site", name="pelvis", pos=(-0.034, 0, -0.055), size=0.005),
            _leg("l"),
            _leg("r"),
        ],
        name="waist",
        pos=(0, 0, 0),
    )
    torso = _el(
        "body",
        [
            _el("freejoint", name="root"),
            _inertial(2.37622, (-0.03, 0.00028, 0.0672), (0.008602, 0.011272, 0.009781)),
            _el("geom", type="box", size=(0.05, 0.075, 0.07), pos=(-0.03, 0, 0.07), rgba=_RGBA["robot"]),
            _el("site", name="torso", pos=(0, 0, 0), size=0.005),
            waist,
            _arm("l", float(load)),
            _arm("r", float(load)),
            _head(),
        ],
        name="torso",
        pos=(0, 0, 0.3),
    )
    platform = _el(
        "body",
        [
            _el("joint", name="platform_x", type="hinge", axis=(1, 0, 0), damping=PLATFORM_DAMPING),
            _el("joint", name="platform_y", type="hinge", axis=(0, 1, 0), damping=PLATFORM_DAMPING),
            _inertial(10.0, (0, 0, -0.02), (0.3, 0.3, 0.6)),
            _el(
                "geom",
                name="platform",
                type="box",
                size=(0.3, 0.3, 0.01),
                pos=(0, 0, -0.01),
                contype=0,
                conaffinity=1,
                rgba=_RGBA["plate"],
            ),
        ],
        name="platform",
        pos=(0, 0, 0),
    )
    actuators = [
        _el(
            "position",
            name=j,
            joint=j,
            kp=SERVO_KP,
            timeconst=SERVO_LAG,
            ctrlrange=_range(j),
            forcerange=(-SERVO_TORQUE, SERVO_TORQUE),
        )
        for j in JOINTS
    ] + [
        _el("position", name=j, joint=j, kp=PLATFORM_KP, ctrlrange=(-PLATFORM_RANGE, PLATFORM_RANGE))
        for j in PLATFORM_JOINTS
    ]
    sensors = [_el("touch", name=s, site=s) for s in SENSORS]
    sensors += [
        _el("framepos", name=f"{s}_pos", objtype="site", objname=s, reftype="xbody", refname="platform")
        for s in SENSORS
    ]
    sensors += [
        _el("framepos", name="pelvis_pos", objtype="site", objname="pelvis", reftype="xbody", refname="platform"),
        _el("framezaxis", name="pelvis_up", objtype="site", objname="pelvis"),
    ]
    body = [
        _el("compiler", angle="radian", autolimits="true"),
        _el(
            "option",
            timestep=TIMESTEP,
            integrator="Euler",
            cone="pyramidal",
            solver="Newton",
            iterations=6,
            ls_iterations=8,
        ),
        _el(
            "default",
            [
                _el("joint", damping=JOINT_DAMPING, armature=ARMATURE),
                _el("geom", contype=0, conaffinity=0, density=0),
                _el("site", group=4),
            ],
        ),
        _el(
            "worldbody",
            [
                _el("light", pos=(0, -1, 2), dir=(0, 0.5, -1)),
                _el("geom", name="floor", type="plane", size=(2, 2, 0.1), pos=(0, 0, -0.3), rgba="0.9 0.9 0.9 1"),
                platform,
                torso,
            ],
        ),
        _el("actuator", actuators),
        _el("sensor", sensors),
    ]
    return "<!-- Generated by tasks/hoap2.py; do not edit. -->\n" + _el("mujoco", body, model="hoap2")


def _range(joint: str) -> tuple[float, float]:
    """A joint's range (the actuator's ctrlrange); the right side mirrors roll and yaw."""
    if joint == "body_joint_1":
        return BODY_RANGE
    if joint.startswith("head"):
        return next(r for n, _a, r, _m in HEAD_CHAIN if n == joint)
    side, suffix = joint[0], joint.split("_", 1)[1]
    chain = {j[0]: (j[2], j[3]) for j in (LEG_CHAIN if "leg" in joint else ARM_CHAIN)}
    axis, (lo, hi) = chain[suffix]
    if side == "r" and axis in "xz":
        return (-hi, -lo)
    return (lo, hi)


# ---------------------------------------------------------------------------------------------
# Indices


@dataclasses.dataclass(frozen=True)
class Layout:
    """Indices into one model's arrays (all Python ints, static under jit).

    Attributes:
      qpos: (25,) qpos address of each robot joint, in :data:`JOINTS` order.
      dof: (25,) dof address of each robot joint.
      legs: (12,) positions of :data:`LEGS` in the 25-joint vector; ``right_leg`` (6,) likewise.
      platform_qpos: (2,) qpos addresses of the platform hinges; ``root_qpos`` the free joint's.
      actuators: (25,) actuator index of each joint; ``platform_actuators`` (2,).
      torso, left_foot, right_foot, waist: body ids (the feet are the ankle-roll bodies).
      left_sole, right_sole: site ids of the sole centres.
      sensors: (8,) site ids of the touch sites, :data:`SENSORS` order; ``sensor_adr`` (8,)
        their sensordata addresses.
      robot_bodies: (nb,) body ids of the robot (the torso's subtree).
    """

    qpos: tuple[int, ...]
    dof: tuple[int, ...]
    legs: tuple[int, ...]
    right_leg: tuple[int, ...]
    platform_qpos: tuple[int, ...]
    root_qpos: int
    actuators: tuple[int, ...]
    platform_actuators: tuple[int, ...]
    torso: int
    waist: int
    left_foot: int
    right_foot: int
    left_sole: int
    right_sole: int
    sensors: tuple[int, ...]
    sensor_adr: tuple[int, ...]
    robot_bodies: tuple[int, ...]


def layout(mj_model: Any) -> Layout:
    """The :class:`Layout` of a model built by :func:`xml`."""
    import mujoco

    def jid(name: str) -> int:
        return mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_JOINT, name)

    def bid(name: str) -> int:
        return mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_BODY, name)

    def sid(name: str) -> int:
        return mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_SITE, name)

    def aid(name: str) -> int:
        return mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_ACTUATOR, name)

    torso = bid("torso")
    robot = tuple(b for b in range(mj_model.nbody) if _descends(mj_model, b, torso))
    return Layout(
        qpos=tuple(int(mj_model.jnt_qposadr[jid(j)]) for j in JOINTS),
        dof=tuple(int(mj_model.jnt_dofadr[jid(j)]) for j in JOINTS),
        legs=tuple(JOINTS.index(j) for j in LEGS),
        right_leg=tuple(JOINTS.index(j) for j in RIGHT_LEG),
        platform_qpos=tuple(int(mj_model.jnt_qposadr[jid(j)]) for j in PLATFORM_JOINTS),
        root_qpos=int(mj_model.jnt_qposadr[jid("root")]),
        actuators=tuple(aid(j) for j in JOINTS),
        platform_actuators=tuple(aid(j) for j in PLATFORM_JOINTS),
        torso=torso,
        waist=bid("waist"),
        left_foot=bid("lleg_joint_6_link"),
        right_foot=bid("rleg_joint_6_link"),
        left_sole=sid("lsole"),
        right_sole=sid("rsole"),
        sensors=tuple(sid(s) for s in SENSORS),
        sensor_adr=tuple(
            int(mj_model.sensor_adr[mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_SENSOR, s)]) for s in SENSORS
        ),
        robot_bodies=robot,
    )


def _descends(mj_model: Any, body: int, root: int) -> bool:
    while body > 0:
        if body == root:
            return True
        body = int(mj_model.body_parentid[body])
    return False


def joint_index(names: Sequence[str]) -> tuple[int, ...]:
    """Positions of joint ``names`` in the 25-joint vector.

    Raises:
      ValueError: a name is not one of :data:`JOINTS` (the message lists them).
    """
    unknown = [n for n in names if n not in JOINTS]
    if unknown:
        raise ValueError(f"joint names {unknown!r} are unknown; allowed are {', '.join(JOINTS)}")
    return tuple(JOINTS.index(n) for n in names)


# ---------------------------------------------------------------------------------------------
# Models


def load(load: float = 1e-6) -> Any:
    """The ``mujoco.MjModel`` of :func:`xml`."""
    return sim.load_mjcf(xml(load))


SCALED_FIELDS = (
    "body_pos",
    "body_ipos",
    "body_inertia",
    "geom_pos",
    "geom_size",
    "geom_rbound",
    "geom_aabb",
    "site_pos",
    "site_size",
    "bvh_aabb",
)


def scale_fields(mj_model: Any, factor: float) -> dict[str, np.ndarray]:
    """The ``MjModel`` fields of the robot with every link length multiplied by ``factor``
    (module docstring): positions and sizes × factor, inertias × factor², masses kept; the
    platform, the floor and the world are unchanged. The torso's own position (its free joint's
    reference) is scaled too, so the model stands on the platform again after a reset.

    Raises:
      ValueError: ``factor`` is not a finite number > 0.
    """
    if not (isinstance(factor, float | int) and math.isfinite(factor) and factor > 0):
        raise ValueError(f"factor={factor!r}: allowed is a finite link-length scale > 0")
    lay = layout(mj_model)
    robot = np.zeros(mj_model.nbody, bool)
    robot[list(lay.robot_bodies)] = True
    geoms = robot[mj_model.geom_bodyid]
    sites = robot[mj_model.site_bodyid]
    out = {name: np.array(getattr(mj_model, name), np.float64) for name in SCALED_FIELDS}
    out["body_pos"][robot] *= factor
    out["body_ipos"][robot] *= factor
    out["body_inertia"][robot] *= factor**2
    out["geom_pos"][geoms] *= factor
    out["geom_size"][geoms] *= factor
    out["geom_rbound"][geoms] *= factor  # the broad phase's bounding spheres and boxes
    out["geom_aabb"][geoms] *= factor
    for b in lay.robot_bodies:  # the bodies' bounding-volume trees (MuJoCo C's mid phase)
        start, count = int(mj_model.body_bvhadr[b]), int(mj_model.body_bvhnum[b])
        if start >= 0:
            out["bvh_aabb"][start : start + count] *= factor
    out["site_pos"][sites] *= factor
    out["site_size"][sites] *= factor
    return out


def scaled_model(mj_model: Any, factor: float) -> Any:
    """A copy of ``mj_model`` with the link lengths scaled (:func:`scale_fields`)."""
    model = copy.copy(mj_model)
    for name, value in scale_fields(mj_model, factor).items():
        getattr(model, name)[:] = value
    return model


# ---------------------------------------------------------------------------------------------
# Postures and synergy configurations

NOMINAL = {
    "lleg_joint_3": -0.35,
    "lleg_joint_4": 0.7,
    "lleg_joint_5": -0.35,
    "rleg_joint_3": -0.35,
    "rleg_joint_4": 0.7,
    "rleg_joint_5": -0.35,
    "larm_joint_2": 1.3,
    "rarm_joint_2": -1.3,
    "larm_joint_4": -0.3,
    "rarm_joint_4": -0.3,
}


def nominal_posture() -> np.ndarray:
    """(25,) the hand-set standing posture the initial posture q_init is solved from: knees bent
    0.7 rad (hip and ankle pitch −0.35, feet flat), arms spread wide (shoulder roll ±1.3 rad,
    thesis Fig. 6.5-A: "to avoid self-collision"), elbows bent 0.3 rad."""
    q = np.zeros(len(JOINTS))
    for name, value in NOMINAL.items():
        q[JOINTS.index(name)] = value
    return q


def robot_index(mj_model: Any):
    """The :class:`mpjax.primitives.synergies.RobotIndex` of a model built by :func:`xml`."""
    from mpjax.primitives import synergies

    return synergies.robot_index(mj_model, JOINTS, root="torso", torso="torso", left_sole="lsole", right_sole="rsole")


def synergy_config(mj_model: Any, **overrides: Any):
    """The :class:`mpjax.primitives.synergies.SynergyConfig` of the thesis: the 12 leg joints,
    the right leg restoring the right foot."""
    from mpjax.primitives import synergies

    lay = layout(mj_model)
    config = synergies.SynergyConfig(robot=robot_index(mj_model), joints=lay.legs, closure=lay.right_leg, **overrides)
    config.validate()
    return config


def synergy_support(config: Any, kind: str = "double"):
    """The :class:`mpjax.primitives.synergies.Support` of double support (SP 9.5 × 14.3 cm) or
    ``kind="left"`` (SS-KS: only the 6 left-leg joints, no closure, the left foot's 9.5 × 6.5 cm)."""
    from mpjax.primitives import synergies

    if kind == "double":
        return synergies.support(config, "double", SP_HALF)
    if kind == "left":
        held = joint_index(RIGHT_LEG)
        return synergies.support(config, "left", (FOOT_LENGTH / 2, FOOT_WIDTH / 2), held=held)
    raise ValueError(f"kind={kind!r}: allowed are 'double', 'left'")
