r"""Simulated edge features ("ECVDs") of a grasp scene: edgels along the primitives' feature lines,
seen from a virtual camera, with position and direction noise.

Kroemer, Detry, Piater, Peters (2010), Sec. 3.1–3.3 and 4.2; spec ``grasping_cgb_reactive.md``
§3.3 (the preshape's local contact line), §3.5 (the detractor fields) and §8.4 item 19 (the
proposal followed here: no ECV vision in simulation, so edgels are sampled from the geometry). The
paper's scene representation holds early-cognitive-vision descriptors (Pugeault et al.): small 3-D
edge segments, each a position v_i and a unit direction e_i; the object's are its ECVD model
projected at the *estimated* object pose, the clutter's are observed where the clutter *is*. The
reactive controller (:mod:`mpjax.grasping.reactive`) consumes them as fixed-capacity arrays with a
``valid`` mask.

Notation (metres, radians; a geom's local frame is MuJoCo's: a box's axes along its half-sizes
(s_x, s_y, s_z), a cylinder's or capsule's axis along local z with radius r and half-length h):

  Δ               the requested edgel spacing (default 0.01)
  L               the length of one feature line;  n = ⌈L / Δ⌉ edgels on it, at the centres of
                  n equal pieces: consecutive edgels L/n ≤ Δ apart, the end ones L/(2n) ≤ Δ/2
                  from the line's ends
  v_i, e_i ∈ ℝ³   edgel centre and unit tangent (world frame; e_i's sign carries no meaning)
  o ∈ ℝ³          the virtual camera's position (world);  o_l the same in a geom's local frame
  n_f             the outward unit normal of a face (or of a curved surface at a point)
  (x, R)          a pose: position and rotation matrix, world = x + R · local
  pose            an object pose as a free joint's qpos (7,): x (3,) then the quaternion
                  (w, x, y, z) of R, MuJoCo's layout

**Feature lines** (§8.4 item 19: "box edges, cylinder rims, capsule silhouette and rim lines"; the
paper is silent on which lines a simulated ECV sensor would see, so this is the choice):

* box: its 12 edges (view-independent). Each edgel carries the outward normals of its edge's two
  faces.
* cylinder: its two rims (circles of radius r at z = ±h; n = ⌈2πr/Δ⌉ each, arc spacing ≤ Δ, chords
  shorter), each rim edgel carrying the cap's normal ±z and the side's radial normal at that
  point; **and** the two contour generators of its side, the view-dependent lines where the side
  turns away from the camera (the outline an image shows; ⌈2h/Δ⌉ edgels each).
* capsule: its whole contour generator seen from o (it has no rims: "rim lines" of the spec are
  read as the outline of its round ends): the side's two contour generators (lines along the
  axis, at the radial direction n with n·(o_l − r n) = 0) plus, on each end sphere, the half of
  that sphere's contour circle (the points c + r n with n·(o_l − c) = r) that lies on the outer
  hemisphere n·(±z) ≥ 0. Exact under perspective, not an orthographic approximation; the arc
  angles are a fixed grid of ⌈2πr/Δ⌉ on the full contour circle (radius r·√(1 − r²/‖o_l − c‖²) ≤ r,
  so ≤ Δ apart), of which those off the outer hemisphere are masked, which keeps the density
  uniform.
* sphere: its contour circle (no grasp scene has one; supported so that every MJX primitive but
  the plane is).

Contour edgels are computed in the geom's local frame from o_l at run time (their count is fixed at
build time), so every edgel of a primitive is a function of (local template, size, pose, camera)
and placing a primitive at a pose equals placing it at the identity with the camera moved by the
inverse pose (tested). Planes, ellipsoids, meshes and height fields are refused.

**Visibility** (the back-face test of §8.4 item 19). An edgel of an edge or a rim is visible when
at least one of its adjacent faces faces the camera, n_f · (o − v_i) > 0 (for a rim, the cap and
the side's normal at that rim point). A box seen from straight above (o inside the vertical slab
over its top face) therefore shows exactly its 4 top edges: every side face is back-facing from
there. Seen from above, in front and to one side, it shows the 4 top edges, the 3 vertical edges
that touch a front-facing side face (2 front faces, one shared), and the 2 bottom edges of the
front-facing side faces; the vertical edge between the two back faces and the 2 bottom edges
under them are hidden (9 of 12). Contour edgels lie on the outline by construction and are
visible (a convex primitive's contour is never occluded by the primitive itself); they vanish
when the camera is inside the infinite cylinder (‖o_l,xy‖ ≤ r) or inside the sphere. For a
convex primitive the back-face test is exact self-occlusion.

**Occlusion between geoms** (on by default; ``EdgelParams.occlusion`` is data, so switching it
off reuses the compiled program: the E·G segment tests always run and the switch masks their
result). An edgel is hidden when the segment from v_i + m·(o − v_i)/‖o − v_i‖ to o (m = ``occlusion_margin``, 1 mm)
passes through the interior of another scene geom: box, cylinder, capsule and sphere, intersected
analytically as parameter intervals of the segment (slabs and quadratics; the edgel's own geom is
left to the back-face test). This also removes edgels that lie inside another geom, e.g. where the
can's handle and spout enter its body, the paddle's handle enters its blade, or consecutive handle
capsules overlap. MJX's ray caster (``mjx.ray``, mujoco-mjx 4.2.0) is not used: it has no
cylinder and needs an ``mjx.Data``, in which the hand would also block the view. Occluders: every
object geom (at the estimated pose, where its edgels are), every placed clutter geom and the
paddle's riser rails (at their true poses). Left out: the hand (the scene is perceived before
the reach, with the hand out of view), and the table, since every scene geom stands on it and
nothing relevant lies beneath (parked clutter slots, 10 m under it, are masked by the scene's
``clutter_active``).

**Sources.** ``source`` says whose edgel it is: :data:`OBJECT` (the target), :data:`CLUTTER` (a
clutter slot) or :data:`SUPPORT` (the paddle's riser: scene geometry that is not clutter).

**Noise** (§8.4 item 19; applied after visibility, so it never changes which edgels are seen).
Position: v_i + ε, ε ~ N(0, σ_p² I₃), σ_p = ``pos_std`` (default 2.5 mm per axis). Direction:
e_i tilted by the angle θ = σ_e ‖ξ_⊥‖ towards ξ_⊥/‖ξ_⊥‖, ξ_⊥ the part of ξ ~ N(0, I₃) orthogonal
to e_i, i.e. rotated about a random axis ⟂ e_i: each of the two tilt components has std σ_e =
``dir_std`` (default 3°) and θ is Rayleigh(σ_e) (E[θ²] = 2σ_e²). The pose-estimate noise (§8.3
item 16: 5 mm, 2–3°) is the caller's: :func:`perturb_pose` draws it, and :func:`observe` places the
object's edgels at whatever pose it is given.

**Default camera** :data:`DEFAULT_CAMERA` = (0.5, −0.5, 0.65) (the paper says only that a stereo
camera looked at the table): 0.96 m from the object's nominal position, 43° above the table, in
front of it and to one side, so the scene's x axis (along which the paddle's handle and the can's
spout point) is seen obliquely and no box face of the object is seen exactly edge-on.

**Shapes and batching.** :func:`scene_model` reads a :class:`~tasks.grasp_scene.GraspScene`'s
``MjModel`` (geom_type, geom_size, geom_pos, geom_quat, geom_bodyid; the object's geoms relative
to its body, the others in the world) into a :class:`SceneEdgels` of fixed capacity E: every
geom's block of edgels has a fixed length, rows beyond a geom's count and every row of a parked
clutter slot are never valid. :func:`stack_scenes` pads several scenes of one structure (one
object, same slots) to common capacities and stacks them, so :func:`observe` vmaps over scenes.
Invalid rows hold finite values that mean nothing: mask with ``valid``. The containers' leaves are
built on the host as NumPy arrays and move to the device when a jitted function receives them.
Float dtype: JAX's default (float32 unless x64 is on).

References: O. Kroemer, R. Detry, J. Piater, J. Peters, "Combining active learning and reactive
control for robot grasping", Robotics and Autonomous Systems 58 (2010) 1105–1116; N. Pugeault,
F. Wörgötter, N. Krüger, "Visual primitives: local, condensed, semantically rich visual descriptors
and their applications in robotics", IJHR 7(3) (2010) (the paper's ref. [31], ECVDs); R. Detry,
N. Pugeault, J. Piater, "A probabilistic framework for 3D visual object representation", IEEE
TPAMI 31(10) (2009) (ref. [10], pose estimation from ECVDs).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.spatial.transform import Rotation
from jax.typing import ArrayLike
from scipy.spatial.transform import Rotation as NpRotation

from mpjax._checks import check_float, concrete
from mpjax._struct import pytree_dataclass, static_field

__all__ = [
    "CLUTTER",
    "DEFAULT_CAMERA",
    "DEFAULT_SPACING",
    "OBJECT",
    "SUPPORT",
    "EdgelParams",
    "Edgels",
    "SceneEdgels",
    "Template",
    "default_params",
    "edge_features",
    "observe",
    "perturb_pose",
    "place_primitive",
    "primitive_template",
    "scene_model",
    "stack_scenes",
]

Leaf = jax.Array | np.ndarray  # a pytree leaf: built on the host (NumPy), traced inside jit/vmap

DEFAULT_SPACING = 0.01
DEFAULT_CAMERA = (0.5, -0.5, 0.65)
POS_STD = 0.0025
DIR_STD = math.radians(3.0)
OCCLUSION_MARGIN = 0.001
POSE_POS_STD = 0.005
POSE_ROT_STD = math.radians(2.5)

OBJECT, CLUTTER, SUPPORT = 0, 1, 2  # Edgels.source
FIXED, LINE, ARC = 0, 1, 2  # Template.kind: an edge or rim edgel; a side contour line; a contour arc
SPHERE, CAPSULE, CYLINDER, BOX = 2, 3, 5, 6  # mujoco.mjtGeom
_TYPES = {SPHERE: "sphere", CAPSULE: "capsule", CYLINDER: "cylinder", BOX: "box"}


# ---------------------------------------------------------------------------------------------
# Containers


@pytree_dataclass
class Template:
    """The edgels of one primitive (or of a scene's primitives, concatenated) in its local frame.

    Attributes (n edgels):
      kind: (n,) int32 :data:`FIXED` (an edge or rim edgel), :data:`LINE` (a side contour line),
        :data:`ARC` (a contour arc of an end sphere or a sphere).
      pos: (n, 3) a FIXED edgel's centre (0 for the others).
      tangent: (n, 3) a FIXED edgel's unit tangent (0 for the others).
      normals: (n, 2, 3) outward normals of a FIXED edgel's two adjacent faces (0 for the others).
      param: (n,) a LINE edgel's axial coordinate t ∈ (−h, h); an ARC edgel's angle on its
        contour circle, in (−π, π).
      sign: (n,) a LINE edgel's side (±1: which of the two contour lines); an ARC edgel's end
        (±1: the capsule end at z = ±h; 0 for a sphere).
      present: (n,) bool, False for padding rows.
    """

    kind: Leaf
    pos: Leaf
    tangent: Leaf
    normals: Leaf
    param: Leaf
    sign: Leaf
    present: Leaf


@pytree_dataclass
class SceneEdgels:
    """A scene's primitives and their edgel templates (built once by :func:`scene_model`).

    Attributes (G geoms, E edgel rows; a leading scene axis after :func:`stack_scenes`):
      geom_id: (G,) int32 MuJoCo geom ids.
      geom_type: (G,) int32 ``mjtGeom`` codes (:data:`BOX`, :data:`CYLINDER`, :data:`CAPSULE`,
        :data:`SPHERE`).
      geom_size: (G, 3) MuJoCo geom sizes (unused entries 0).
      geom_pos, geom_rot: (G, 3), (G, 3, 3) the geom's pose in its parent frame: the object's
        body frame for object geoms, the world for the others.
      on_object: (G,) bool, the geom belongs to the target object (placed at the given pose).
      active: (G,) bool, False for a parked clutter slot.
      source: (G,) int32 :data:`OBJECT`, :data:`CLUTTER` or :data:`SUPPORT`.
      owner: (E,) int32 the row's geom, an index into the G geoms.
      edgels: the (E,) rows' :class:`Template` in their geoms' local frames.
      object_pose0: (7,) the object's nominal pose (the model's qpos0 of its free joint).
      spacing: the edgel spacing Δ it was built with (static).
    """

    geom_id: Leaf
    geom_type: Leaf
    geom_size: Leaf
    geom_pos: Leaf
    geom_rot: Leaf
    on_object: Leaf
    active: Leaf
    source: Leaf
    owner: Leaf
    edgels: Template
    object_pose0: Leaf
    spacing: float = static_field(default=DEFAULT_SPACING)


@pytree_dataclass
class EdgelParams:
    """What one may sweep: the camera and the noise.

    Attributes:
      camera: (3,) the virtual camera's position (world).
      pos_std: () σ_p, the position noise per axis (metres, ≥ 0).
      dir_std: () σ_e, the direction noise per tilt component (radians, ≥ 0).
      occlusion_margin: () m, how far from an edgel the occlusion segment starts (metres, ≥ 0).
      occlusion: () bool, whether occlusion between geoms hides edgels (data, not a program
        switch: the test always runs, E·G segment tests, and this masks its result).
    """

    camera: Leaf
    pos_std: Leaf
    dir_std: Leaf
    occlusion_margin: Leaf
    occlusion: Leaf


@pytree_dataclass
class Edgels:
    """Observed edge features of one scene (E rows; mask with ``valid``).

    Attributes:
      positions: (E, 3) edgel centres v_i (world).
      directions: (E, 3) unit tangents e_i (world; the sign carries no meaning).
      valid: (E,) bool: present, of a placed geom, visible and not occluded.
      source: (E,) int32 :data:`OBJECT`, :data:`CLUTTER` or :data:`SUPPORT`.
      geom: (E,) int32 the MuJoCo geom id it belongs to.
    """

    positions: jax.Array
    directions: jax.Array
    valid: jax.Array
    source: jax.Array
    geom: jax.Array


def _host(x: Any) -> np.ndarray:
    """A NumPy leaf in JAX's default dtype (float32 unless x64 is on): built on the host, moved to
    the device when a jitted function receives it (no eager device op per leaf)."""
    x = np.asarray(x)
    return x.astype(jax.dtypes.canonicalize_dtype(x.dtype), copy=False)


def default_params(
    camera: Sequence[float] = DEFAULT_CAMERA,
    pos_std: float = POS_STD,
    dir_std: float = DIR_STD,
    occlusion_margin: float = OCCLUSION_MARGIN,
    occlusion: bool = True,
) -> EdgelParams:
    """:class:`EdgelParams` with the module's defaults (camera (0.5, −0.5, 0.65), σ_p = 2.5 mm,
    σ_e = 3°, margin 1 mm, occlusion on); arguments override them.

    Raises:
      ValueError: a camera that is not 3 finite numbers, a negative or non-finite noise or margin.
    """
    cam = np.asarray(camera, dtype=np.float64)
    if cam.shape != (3,) or not np.all(np.isfinite(cam)):
        raise ValueError(f"camera={camera!r}: allowed is a finite position of shape (3,)")
    for name, value in (("pos_std", pos_std), ("dir_std", dir_std), ("occlusion_margin", occlusion_margin)):
        check_float(name, value, 0.0, low_open=False)
    return EdgelParams(
        camera=_host(cam),
        pos_std=_host(float(pos_std)),
        dir_std=_host(float(dir_std)),
        occlusion_margin=_host(float(occlusion_margin)),
        occlusion=_host(bool(occlusion)),
    )


# ---------------------------------------------------------------------------------------------
# Templates (NumPy, build time)


def _check_spacing(spacing: Any) -> float:
    ok = isinstance(spacing, int | float | np.integer | np.floating) and not isinstance(spacing, bool)
    if not ok or not math.isfinite(spacing) or spacing <= 0:
        raise ValueError(f"spacing={spacing!r}: allowed is a finite number > 0 (metres)")
    return float(spacing)


def _count(length: float, spacing: float) -> int:
    """⌈L/Δ⌉ (at least 1), robust to L/Δ landing a rounding error above an integer."""
    return max(1, math.ceil(round(length / spacing, 9)))


def _midpoints(n: int) -> np.ndarray:
    return (np.arange(n) + 0.5) / n


def _rows(kind, pos=None, tangent=None, normals=None, param=None, sign=None) -> dict[str, np.ndarray]:
    n = len(kind)
    z = np.zeros
    return {
        "kind": np.asarray(kind, np.int32),
        "pos": z((n, 3)) if pos is None else np.asarray(pos, float),
        "tangent": z((n, 3)) if tangent is None else np.asarray(tangent, float),
        "normals": z((n, 2, 3)) if normals is None else np.asarray(normals, float),
        "param": z(n) if param is None else np.asarray(param, float),
        "sign": z(n) if sign is None else np.asarray(sign, float),
        "present": np.ones(n, bool),
    }


def _concat(parts: Sequence[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def _box_rows(half: np.ndarray, spacing: float) -> dict[str, np.ndarray]:
    eye = np.eye(3)
    parts = []
    for i in range(3):  # the 4 edges along axis i, at the sign pairs of the other two axes
        j, k = (i + 1) % 3, (i + 2) % 3
        n = _count(2 * half[i], spacing)
        t = -half[i] + 2 * half[i] * _midpoints(n)
        for sj in (-1.0, 1.0):
            for sk in (-1.0, 1.0):
                pos = np.outer(t, eye[i]) + sj * half[j] * eye[j] + sk * half[k] * eye[k]
                normals = np.broadcast_to(np.stack([sj * eye[j], sk * eye[k]]), (n, 2, 3))
                parts.append(_rows(np.full(n, FIXED), pos, np.tile(eye[i], (n, 1)), normals))
    return _concat(parts)


def _rim_rows(r: float, h: float, spacing: float) -> dict[str, np.ndarray]:
    n = _count(2 * math.pi * r, spacing)
    phi = 2 * math.pi * _midpoints(n)
    radial = np.stack([np.cos(phi), np.sin(phi), np.zeros(n)], -1)
    tangent = np.stack([-np.sin(phi), np.cos(phi), np.zeros(n)], -1)
    parts = []
    for sz in (-1.0, 1.0):
        pos = r * radial + np.array([0.0, 0.0, sz * h])
        cap = np.broadcast_to(np.array([0.0, 0.0, sz]), (n, 3))
        parts.append(_rows(np.full(n, FIXED), pos, tangent, np.stack([cap, radial], 1)))
    return _concat(parts)


def _line_rows(h: float, spacing: float) -> list[dict[str, np.ndarray]]:
    if h <= 0:
        return []
    n = _count(2 * h, spacing)
    t = -h + 2 * h * _midpoints(n)
    return [_rows(np.full(n, LINE), param=t, sign=np.full(n, s)) for s in (-1.0, 1.0)]


def _arc_rows(r: float, ends: Sequence[float], spacing: float) -> list[dict[str, np.ndarray]]:
    n = _count(2 * math.pi * r, spacing)
    phi = -math.pi + 2 * math.pi * _midpoints(n)
    return [_rows(np.full(n, ARC), param=phi, sign=np.full(n, end)) for end in ends]


def _template_rows(geom_type: Any, size: Any, spacing: float) -> dict[str, np.ndarray]:
    if isinstance(geom_type, bool) or not isinstance(geom_type, int | np.integer) or int(geom_type) not in _TYPES:
        allowed = ", ".join(f"{k} ({v})" for k, v in sorted(_TYPES.items()))
        raise ValueError(f"geom_type={geom_type!r}: allowed are the mjtGeom codes {allowed}")
    geom_type = int(geom_type)
    need = {BOX: 3, CYLINDER: 2, CAPSULE: 2, SPHERE: 1}[geom_type]
    s = np.asarray(size, dtype=np.float64).reshape(-1)
    if s.size < need or not np.all(np.isfinite(s[:need])) or np.any(s[:need] <= 0):
        raise ValueError(
            f"size={size!r} for a {_TYPES[geom_type]}: allowed are {need} finite positive numbers "
            "(MuJoCo's geom_size: box half-sizes, cylinder/capsule radius and half-length, sphere radius)"
        )
    if geom_type == BOX:
        return _box_rows(s[:3], spacing)
    if geom_type == CYLINDER:
        return _concat([_rim_rows(s[0], s[1], spacing), *_line_rows(s[1], spacing)])
    if geom_type == CAPSULE:
        return _concat([*_line_rows(s[1], spacing), *_arc_rows(s[0], (-1.0, 1.0), spacing)])
    return _concat(_arc_rows(s[0], (0.0,), spacing))


def _as_template(rows: dict[str, np.ndarray]) -> Template:
    return Template(**{k: _host(v) for k, v in rows.items()})


def primitive_template(geom_type: int, size: ArrayLike, spacing: float = DEFAULT_SPACING) -> Template:
    """The edgels of one primitive in its local frame (see the module docstring for which lines).

    Args:
      geom_type: ``mjtGeom`` code: :data:`BOX` (6), :data:`CYLINDER` (5), :data:`CAPSULE` (3) or
        :data:`SPHERE` (2).
      size: MuJoCo's geom size: (s_x, s_y, s_z) half-sizes of a box, (r, h) of a cylinder or
        capsule, (r,) of a sphere (extra entries ignored).
      spacing: Δ > 0, the largest distance between consecutive edgels of a line (metres).

    Returns:
      a :class:`Template` of n rows (box: 4(⌈2s_x/Δ⌉ + ⌈2s_y/Δ⌉ + ⌈2s_z/Δ⌉); cylinder:
      2⌈2πr/Δ⌉ + 2⌈2h/Δ⌉; capsule: 2⌈2h/Δ⌉ + 2⌈2πr/Δ⌉; sphere: ⌈2πr/Δ⌉).

    Raises:
      ValueError: unsupported geom type, bad size, bad spacing.
    """
    return _as_template(_template_rows(geom_type, size, _check_spacing(spacing)))


# ---------------------------------------------------------------------------------------------
# Placing edgels (JAX)


def _unit(v: jax.Array) -> jax.Array:
    n = jnp.linalg.norm(v)
    return v / jnp.where(n > 0, n, 1.0)


def _edgel_local(kind, pos, tangent, normals, param, sign, size, cam):
    """One edgel in its geom's local frame, seen from the camera at ``cam`` (local, (3,)).

    Returns (centre (3,), unit tangent (3,), visible ()).
    """
    r, h = size[0], size[1]
    z = jnp.array([0.0, 0.0, 1.0], dtype=cam.dtype)
    # an edge or rim: visible if an adjacent face faces the camera
    vis_fixed = jnp.any(normals @ (cam - pos) > 0)
    # a side contour line: the radial direction n ⟂ z with n·(o_l − r n) = 0, i.e. n·w = r
    w = cam * jnp.array([1.0, 1.0, 0.0], dtype=cam.dtype)
    d = jnp.linalg.norm(w)
    wh = _unit(w)
    c = jnp.clip(r / jnp.where(d > 0, d, 1.0), 0.0, 1.0)
    n_line = c * wh + sign * jnp.sqrt(1.0 - c * c) * jnp.cross(z, wh)
    p_line = r * n_line + param * z
    vis_line = d > r
    # a contour arc of the sphere at centre ce = sign·h·z: points ce + r n with n·(o_l − ce) = r
    ce = sign * h * z
    u = cam - ce
    big_d = jnp.linalg.norm(u)
    uh = _unit(u)
    out = sign * z  # the end's outward axis (0 for a sphere)
    b1 = out - jnp.dot(out, uh) * uh
    # any direction ⟂ uh when the end's axis is along the view (or for a sphere)
    other = jnp.eye(3, dtype=cam.dtype)[jnp.argmin(jnp.abs(uh))]
    fallback = other - jnp.dot(other, uh) * uh
    b1 = _unit(jnp.where(jnp.linalg.norm(b1) > 1e-6, b1, fallback))
    b2 = jnp.cross(uh, b1)
    ca = jnp.clip(r / jnp.where(big_d > 0, big_d, 1.0), 0.0, 1.0)
    n_arc = ca * uh + jnp.sqrt(1.0 - ca * ca) * (jnp.cos(param) * b1 + jnp.sin(param) * b2)
    p_arc = ce + r * n_arc
    e_arc = -jnp.sin(param) * b1 + jnp.cos(param) * b2
    vis_arc = (big_d > r) & (jnp.dot(n_arc, out) >= 0)

    p = jnp.where(kind == FIXED, pos, jnp.where(kind == LINE, p_line, p_arc))
    e = jnp.where(kind == FIXED, tangent, jnp.where(kind == LINE, z, e_arc))
    vis = jnp.where(kind == FIXED, vis_fixed, jnp.where(kind == LINE, vis_line, vis_arc))
    return p, e, vis


def _edgel_world(kind, pos, tangent, normals, param, sign, size, x, rot, camera):
    """One edgel of a geom at pose (x, rot), camera in the world. Returns world (v, e, visible)."""
    cam = rot.T @ (camera - x)
    p, e, vis = _edgel_local(kind, pos, tangent, normals, param, sign, size, cam)
    return x + rot @ p, rot @ e, vis


def _template_args(t: Template):
    return t.kind, t.pos, t.tangent, t.normals, t.param, t.sign


def place_primitive(
    template: Template, size: ArrayLike, pos: ArrayLike, rot: ArrayLike, camera: ArrayLike
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """The edgels of one primitive at a pose, seen from ``camera`` (no occlusion, no noise).

    Args:
      template: the primitive's :class:`Template` (n rows), from :func:`primitive_template`.
      size: (3,) its MuJoCo geom size (zero-padded).
      pos: (3,) position and ``rot`` (3, 3) rotation of its frame (world = pos + rot · local).
      camera: (3,) camera position (world).

    Returns:
      positions (n, 3), unit tangents (n, 3) and visible (n,) bool (back-face test; contour
      edgels exist; padding rows are never visible).
    """
    size, pos, rot, camera = (jnp.asarray(a) for a in (size, pos, rot, camera))
    template = jax.tree.map(jnp.asarray, template)
    _check_shape("size", size, (3,))
    _check_shape("pos", pos, (3,))
    _check_shape("rot", rot, (3, 3))
    _check_shape("camera", camera, (3,))
    fn: Callable[..., Any] = jax.vmap(_edgel_world, in_axes=(0, 0, 0, 0, 0, 0, None, None, None, None))
    v, e, vis = fn(*_template_args(template), size, pos, rot, camera)
    return v, e, vis & template.present


# -- occlusion: does the segment p + t v, t ∈ (t0, 1), enter a geom's interior? ----------------


def _slab(p, v, s):
    """Interval (lo, hi) of t with |p + t v| < s, per component."""
    tiny = 1e-12
    par = jnp.abs(v) <= tiny
    vs = jnp.where(par, 1.0, v)
    t1, t2 = (-s - p) / vs, (s - p) / vs
    inside = jnp.abs(p) < s
    lo = jnp.where(par, jnp.where(inside, -jnp.inf, jnp.inf), jnp.minimum(t1, t2))
    hi = jnp.where(par, jnp.where(inside, jnp.inf, -jnp.inf), jnp.maximum(t1, t2))
    return lo, hi


def _ball(q, w, r):
    """Interval (lo, hi) of t with ‖q + t w‖ < r."""
    a, b, c = jnp.dot(w, w), jnp.dot(q, w), jnp.dot(q, q) - r * r
    disc = b * b - a * c
    ok = (a > 1e-18) & (disc > 0)
    sq = jnp.sqrt(jnp.where(ok, disc, 0.0))
    aa = jnp.where(ok, a, 1.0)
    still = jnp.where(c < 0, -jnp.inf, jnp.inf)  # a ≈ 0: the segment stays where it starts
    lo = jnp.where(ok, (-b - sq) / aa, jnp.where(a > 1e-18, jnp.inf, still))
    hi = jnp.where(ok, (-b + sq) / aa, jnp.where(a > 1e-18, -jnp.inf, -still))
    return lo, hi


def _segment_enters(p, v, geom_type, size, t0):
    """Whether p + t v (local frame of the geom), t ∈ (t0, 1), passes through its interior."""
    r, h = size[0], size[1]

    def hits(lo, hi):
        return jnp.maximum(lo, t0) < jnp.minimum(hi, 1.0)

    lo, hi = _slab(p, v, size)
    box = hits(jnp.max(lo), jnp.min(hi))
    # a cylinder (and a capsule's middle): inside the infinite cylinder ‖(x, y)‖ < r and |z| < h
    flat = jnp.array([1.0, 1.0, 0.0], dtype=p.dtype)
    rlo, rhi = _ball(p * flat, v * flat, r)
    zlo, zhi = _slab(p[2], v[2], h)
    cylinder = hits(jnp.maximum(rlo, zlo), jnp.minimum(rhi, zhi))
    # a capsule: that cylinder and the balls at its ends; a sphere is a capsule with h = 0 (its size
    # is (r, 0, 0)), whose cylinder part is empty
    off = jnp.array([0.0, 0.0, 1.0], dtype=p.dtype) * h
    capsule = cylinder | hits(*_ball(p - off, v, r)) | hits(*_ball(p + off, v, r))
    return jnp.where(geom_type == BOX, box, jnp.where(geom_type == CYLINDER, cylinder, capsule))


def _occluded(v, own, camera, margin, geom_x, geom_r, geom_type, geom_size, active):
    """Whether the edgel at v (owned by geom ``own``) is hidden by another active geom."""
    seg = camera - v
    t0 = margin / jnp.maximum(jnp.linalg.norm(seg), 1e-9)

    def one(x, rot, gtype, size):
        return _segment_enters(rot.T @ (v - x), rot.T @ seg, gtype, size, t0)

    hit = jax.vmap(one)(geom_x, geom_r, geom_type, geom_size)
    others = jnp.arange(geom_type.shape[0]) != own
    return jnp.any(hit & others & active)


# ---------------------------------------------------------------------------------------------
# Scenes


def _check_shape(name: str, value: Any, shape: tuple[int, ...]) -> None:
    if tuple(np.shape(value)) != shape:
        raise ValueError(f"{name} has shape {tuple(np.shape(value))}: allowed is shape {shape}")


def _scene_geoms(scene: Any) -> list[tuple[int, int]]:
    """(geom id, source) of a GraspScene's edge-bearing geoms, in a fixed order."""
    ids = getattr(scene, "ids", None)
    m = getattr(scene, "mj_model", None)
    names = ("object_geoms", "riser_geoms", "clutter_geoms", "clutter_active", "object_qpos")
    if m is None or ids is None or not all(hasattr(ids, k) for k in names):
        raise ValueError(
            f"scene={type(scene).__name__}: allowed is a GraspScene (tasks.grasp_scene.make_scene), "
            "with mj_model and ids.object_geoms, riser_geoms, clutter_geoms, clutter_active"
        )
    return (
        [(int(g), OBJECT) for g in ids.object_geoms]
        + [(int(g), SUPPORT) for g in ids.riser_geoms]
        + [(int(g), CLUTTER) for g in ids.clutter_geoms]
    )


def _required(scene: Any, spacing: float) -> list[int]:
    m = scene.mj_model
    return [len(_template_rows(int(m.geom_type[g]), m.geom_size[g], spacing)["kind"]) for g, _ in _scene_geoms(scene)]


def scene_model(scene: Any, *, spacing: float = DEFAULT_SPACING, capacity: Sequence[int] | None = None) -> SceneEdgels:
    """Read a grasp scene's object, riser and clutter geoms into fixed-capacity edgel templates.

    Args:
      scene: a ``tasks.grasp_scene.GraspScene`` (read through its ``mj_model`` and ``ids``).
      spacing: Δ > 0 (metres).
      capacity: rows per geom (G ints, in the order object geoms, riser geoms, clutter slots),
        each ≥ that geom's count; ``None`` gives each geom its own count.

    Returns:
      a :class:`SceneEdgels` with E = Σ capacity rows.

    Raises:
      ValueError: not a GraspScene, bad spacing, an unsupported geom, capacity of the wrong
        length or too small, object geoms on several bodies, a non-object geom not in the world.
    """
    spacing = _check_spacing(spacing)
    geoms = _scene_geoms(scene)
    m, ids = scene.mj_model, scene.ids
    obj_bodies = {int(m.geom_bodyid[g]) for g, s in geoms if s == OBJECT}
    if len(obj_bodies) != 1:
        raise ValueError(f"scene.ids.object_geoms lie on bodies {sorted(obj_bodies)}: allowed is exactly one body")
    world = [g for g, s in geoms if s != OBJECT and int(m.geom_bodyid[g]) != 0]
    if world:
        raise ValueError(f"clutter/riser geoms {world} are not world geoms: allowed are static geoms of body 0")
    rows = [_template_rows(int(m.geom_type[g]), m.geom_size[g], spacing) for g, _ in geoms]
    counts = [len(r["kind"]) for r in rows]
    if capacity is None:
        capacity = counts
    cap = list(capacity)
    if len(cap) != len(counts) or any(
        isinstance(c, bool) or not isinstance(c, int | np.integer) or c < n for c, n in zip(cap, counts, strict=False)
    ):
        raise ValueError(f"capacity={capacity!r}: allowed are {len(counts)} integers ≥ the geoms' counts {counts}")
    padded = []
    for r, c in zip(rows, cap, strict=True):
        pad = int(c) - len(r["kind"])
        padded.append({k: np.concatenate([v, np.zeros((pad, *v.shape[1:]), v.dtype)]) for k, v in r.items()})
    owner = np.concatenate([np.full(int(c), i, np.int32) for i, c in enumerate(cap)])
    active = {int(g): bool(a) for g, a in zip(ids.clutter_geoms, ids.clutter_active, strict=True)}
    gid = np.array([g for g, _ in geoms], np.int32)
    quat = np.asarray(m.geom_quat[gid], np.float64)
    size = np.zeros((len(gid), 3))
    size[:, : m.geom_size.shape[1]] = m.geom_size[gid]
    q0 = np.asarray(m.qpos0[int(ids.object_qpos) : int(ids.object_qpos) + 7], np.float64)
    return SceneEdgels(
        geom_id=_host(gid),
        geom_type=_host(np.asarray(m.geom_type[gid], np.int32)),
        geom_size=_host(size),
        geom_pos=_host(np.asarray(m.geom_pos[gid], np.float64)),
        geom_rot=_host(NpRotation.from_quat(quat, scalar_first=True).as_matrix()),
        on_object=_host(np.array([s == OBJECT for _, s in geoms])),
        active=_host(np.array([active.get(g, True) for g, _ in geoms])),
        source=_host(np.array([s for _, s in geoms], np.int32)),
        owner=_host(owner),
        edgels=_as_template(_concat(padded)),
        object_pose0=_host(q0),
        spacing=spacing,
    )


def stack_scenes(scenes: Sequence[Any], *, spacing: float = DEFAULT_SPACING) -> SceneEdgels:
    """:func:`scene_model` of several scenes of one structure, padded to common capacities (the
    largest count of each geom) and stacked along a leading scene axis S, for ``vmap``.

    Raises:
      ValueError: no scenes, or scenes whose edge-bearing geoms differ in number, type or source
        (different objects, or a clean scene among cluttered ones); the errors of
        :func:`scene_model`.
    """
    spacing = _check_spacing(spacing)
    if len(scenes) == 0:
        raise ValueError("scenes=[]: allowed is a non-empty sequence of GraspScenes")

    def structure(s):
        return [(int(s.mj_model.geom_type[g]), src) for g, src in _scene_geoms(s)]

    first = structure(scenes[0])
    for k, s in enumerate(scenes):
        if structure(s) != first:
            raise ValueError(
                f"scenes[{k}] has geoms (type, source) {structure(s)}: allowed is the structure of scenes[0], "
                f"{first} (one object, the same clutter slots)"
            )
    cap = np.max(np.array([_required(s, spacing) for s in scenes]), axis=0).tolist()
    models = [scene_model(s, spacing=spacing, capacity=cap) for s in scenes]
    return jax.tree.map(lambda *xs: _host(np.stack(xs)), *models)


def _pose_matrix(pose: jax.Array) -> tuple[jax.Array, jax.Array]:
    return pose[:3], Rotation.from_quat(jnp.roll(pose[3:], -1)).as_matrix()


def _check_inputs(model: SceneEdgels, object_pose: Any, params: EdgelParams) -> None:
    if not isinstance(model, SceneEdgels):
        raise ValueError(f"model={type(model).__name__}: allowed is a SceneEdgels (scene_model, stack_scenes)")
    if model.owner.ndim != 1:
        raise ValueError(
            f"model has a leading axis of size {model.owner.shape[0]}: allowed is one scene (vmap over stack_scenes)"
        )
    _check_shape("object_pose", object_pose, (7,))
    _check_shape("params.camera", params.camera, (3,))
    _check_shape("params.occlusion", params.occlusion, ())
    for name in ("pos_std", "dir_std", "occlusion_margin"):
        value = getattr(params, name)
        _check_shape(f"params.{name}", value, ())
        v = concrete(value)
        if v is not None and not (np.isfinite(v) and v >= 0):
            raise ValueError(f"params.{name}={float(v)!r}: allowed is a finite number ≥ 0")


def edge_features(model: SceneEdgels, object_pose: ArrayLike, params: EdgelParams | None = None) -> Edgels:
    """The scene's visible edgels, without noise: object edgels at ``object_pose``, the others at
    their true poses.

    Args:
      model: one scene's :class:`SceneEdgels` (E rows).
      object_pose: (7,) the object pose to place its edgels at (position, quaternion w x y z).
      params: camera and occlusion switch (:func:`default_params` if None; the noise is unused).

    Returns:
      :class:`Edgels` (E rows).

    Raises:
      ValueError: bad shapes, a model with a scene axis, negative or non-finite noise or margin.
    """
    params = default_params() if params is None else params
    _check_inputs(model, object_pose, params)
    model, params = jax.tree.map(jnp.asarray, (model, params))  # host leaves (no-ops under jit)
    pose = jnp.asarray(object_pose)
    ox, orot = _pose_matrix(pose)
    obj = model.on_object
    geom_x = jnp.where(obj[:, None], ox[None, :] + model.geom_pos @ orot.T, model.geom_pos)
    geom_r = jnp.where(obj[:, None, None], jnp.einsum("ij,gjk->gik", orot, model.geom_rot), model.geom_rot)
    own = model.owner
    cam = jnp.asarray(params.camera)
    fn: Callable[..., Any] = jax.vmap(_edgel_world, in_axes=(0, 0, 0, 0, 0, 0, 0, 0, 0, None))
    t = model.edgels
    v, e, vis = fn(*_template_args(t), model.geom_size[own], geom_x[own], geom_r[own], cam)
    occ = jax.vmap(_occluded, in_axes=(0, 0, None, None, None, None, None, None, None))(
        v, own, cam, params.occlusion_margin, geom_x, geom_r, model.geom_type, model.geom_size, model.active
    )
    valid = vis & t.present & model.active[own] & ~(occ & params.occlusion)
    return Edgels(positions=v, directions=e, valid=valid, source=model.source[own], geom=model.geom_id[own])


def _tilt(e: jax.Array, xi: jax.Array, std: jax.Array) -> jax.Array:
    """e tilted by θ = std·‖ξ_⊥‖ towards ξ_⊥ (ξ_⊥ = ξ's part ⟂ e); sin(θ)/‖ξ_⊥‖ via sinc."""
    perp = xi - jnp.dot(xi, e) * e
    rho = jnp.linalg.norm(perp)
    theta = std * rho
    return jnp.cos(theta) * e + std * jnp.sinc(theta / jnp.pi) * perp


def observe(key: jax.Array, model: SceneEdgels, object_pose: ArrayLike, params: EdgelParams | None = None) -> Edgels:
    """The scene's edge features as a sensor reports them: :func:`edge_features` plus noise.

    Args:
      key: PRNG key.
      model: one scene's :class:`SceneEdgels` (E rows; vmap over :func:`stack_scenes`).
      object_pose: (7,) the *estimated* object pose (position, quaternion w x y z), e.g. from
        :func:`perturb_pose` of the true one.
      params: camera, σ_p, σ_e, occlusion (:func:`default_params` if None).

    Returns:
      :class:`Edgels` (E rows): positions + N(0, σ_p² I), directions tilted by Rayleigh(σ_e)
      angles (unit); ``valid`` as without noise.

    Raises:
      ValueError: as :func:`edge_features`.
    """
    params = default_params() if params is None else params
    clean = edge_features(model, object_pose, params)
    eps, xi = jax.random.normal(key, (2, *clean.positions.shape), clean.positions.dtype)  # both noises, one draw
    positions = clean.positions + jnp.asarray(params.pos_std) * eps
    directions = jax.vmap(_tilt, in_axes=(0, 0, None))(clean.directions, xi, jnp.asarray(params.dir_std))
    return dataclasses.replace(clean, positions=positions, directions=directions)


def perturb_pose(
    key: jax.Array, pose: ArrayLike, pos_std: ArrayLike = POSE_POS_STD, rot_std: ArrayLike = POSE_ROT_STD
) -> jax.Array:
    """A pose estimate: the true ``pose`` (7,) with position noise x + ε, ε ~ N(0, pos_std² I₃), and
    rotation noise R' = exp([ω]×) R, ω ~ N(0, rot_std² I₃) (a small rotation about the world axes
    through the object's origin), spec §8.3 item 16: 5 mm, 2–3°; defaults 5 mm and 2.5° per axis.

    Returns:
      (7,) position and unit quaternion (w, x, y, z), w's sign as from the composition.

    Raises:
      ValueError: pose not of shape (7,), negative or non-finite noise.
    """
    _check_shape("pose", pose, (7,))
    for name, value in (("pos_std", pos_std), ("rot_std", rot_std)):
        v = concrete(value)
        if v is not None and not (v.shape == () and np.isfinite(v) and v >= 0):
            raise ValueError(f"{name}={value!r}: allowed is a finite number ≥ 0")
    pose = jnp.asarray(pose)
    eps, xi = jax.random.normal(key, (2, 3), pose.dtype)
    x = pose[:3] + pos_std * eps
    omega = rot_std * xi
    q = (Rotation.from_rotvec(omega) * Rotation.from_quat(jnp.roll(pose[3:], -1))).as_quat()
    return jnp.concatenate([x, jnp.roll(q, 1)])
