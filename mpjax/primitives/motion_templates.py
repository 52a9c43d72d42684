r"""Motion templates: parametrised, temporally extended actions (executed by :mod:`mpjax.primitives.smdp`).

A **motion template** m_p (thesis §5.2.3, Ch. 7 §7.2) has a k_p-dimensional parameter space
W_p ⊆ ℝ^{k_p}, a parametrised policy u_p(s, t; w_p) (t is the time spent in the template)
and a termination condition c_p(s, t; w_p). At each decision time σ_k an agent picks a
template from the allowed set A(σ_k) together with its parameters; the template runs until
c_p fires, which is the next decision time σ_{k+1}. Executing templates is a
continuous-time semi-MDP (thesis Eqs. 7.1–7.2): a template execution is one SMDP
transition ⟨s_k, (p, w_p), r_k, d_k, s_{k+1}⟩ with duration d_k, discounted by e^{−β d_k}.

Notation
--------
n joints (= the task's action size A), t time since the template started (s), x = t/d the
template's phase, q, q̇ ∈ ℝⁿ joint positions and velocities, u ∈ ℝⁿ torques, u_t the last
torque of the previous template, P templates in a library, W the largest k_p, T the
horizon (control steps), Δt the control step, β the SMDP discount rate.

Ch. 7 sigmoid torque profiles (thesis Table 7.1; ``torque_templates``)
-------------------------------------------------------------------
With 1 − 2/(1 + e^{v}) = tanh(v/2), per joint j:

* m0 (first template): u = a0 (1 − 2/(1 + exp(o0 − o0 t/d0))) = a0 tanh(o0/2 · (1 − x)),
  from a0 tanh(o0/2) at t = 0 down to 0 at t = d0. Parameters [a (n), o (n), d].
* m1 (rising half of a positive peak): u = a1 (2/(1 + exp(−6 o1 t/d1)) − 1)
  = a1 tanh(3 o1 x), from 0 at t = 0 to a1 tanh(3 o1) at t = d1. m3 = −m1 (negative peak).
  Parameters [a (n), o (n), d].
* m2 (falling half): u = a2 (1 − 2/(1 + exp(o2 − o2 t/d2))) = a2 tanh(o2/2 · (1 − x)) with the
  height a2 fixed by u_t, the last torque of the previous template (so the template's
  state is the task state extended by u_t). m4 = m2 for the negative peak. Parameters
  [o (n), d].
* m5 (balancer): u = −K1 q − K2 q̇, K1, K2 ∈ ℝ^{n×n} (1-link: the scalars k1, k2 of Table 7.1).
  Parameters [K1 row-major, K2 row-major]; runs for a fixed 20 s, then the episode ends.

Parameter counts (§7.8.2): 1-link 3/3/2/3/2/2, 2-link 5/5/3/5/3/8 for m0…m5.

Sequencing (§7.8.1): start with m0; then the peaks in the fixed order m3, m4, m1, m2, m3, …
or the balancer m5. :func:`allowed_mask` gives A(σ_k) from the previous template.

Ch. 7 push recovery (§7.8.3, 2-link balancing; ``push_recovery_templates``): m0 holds the
upright posture with the linear controller u = −K1 q − K2 q̇ (2n² gains; terminal, until the
episode ends), m1 drives to a set-point p for a duration d, u = K1 (p − q) − K2 q̇ (2n² + n + 1
= 11 parameters for the 2-link). The agent picks m0 directly (ankle strategy) or m1 then m0
(ankle-hip strategy). **Chosen:** the set-point controller has the same form as the balancer
(full gain matrices, no feed-forward), as the parameter count 8 + 2 + 1 implies.

Ch. 10 velocity profiles (thesis Ch. 10 appendix; ``velocity_templates``)
----------------------------------------------------------------------
A desired velocity v_D(t) per joint is integrated to q_D(t) = q(0) + ∫₀ᵗ v_D and tracked by
u = K_P (q_D − q) + K_D (v_D − q̇) (diagonal gains, 2 per joint), saturated at the torque
limits. q(0), v(0) are the joint state the template started from.

* m1 (approach a set-point p1): acceleration for t ∈ [0, d1],
  v_D = −k1 (1 − 2/(1 + exp(−6 c1 t/d1))) + v(0) = v(0) + k1 tanh(3 c1 t/d1);
  deceleration for t ∈ [d1, d1 + d2], v_D = k̃1 (1 − 2/(1 + exp(−6 c2 (1 − (t − d1)/d2))))
  = −k̃1 tanh(3 c2 (1 − (t − d1)/d2)), which is 0 at t = d1 + d2. With
  A = d1/(3c1) ln cosh(3c1), B = d2/(3c2) ln cosh(3c2), T_i = tanh(3 c_i):
  k̃1 = −(v(0) + k1 T1)/T2 (no velocity jump at d1) and
  k1 = [p1 − q(0) − v(0) d1 − v(0) B/T2] / [A + T1 B/T2] (q_D(d1 + d2) = p1).
  d1, d2 are shared by all joints; per joint c1, c2, p1, K_P, K_D: 2 + 5n parameters
  (12 for the 2-link, 22 for the 4-link), laid out [d1, d2, c1, c2, p1, K_P, K_D].
* m2 (stabilise at upright): the same acceleration with its own d1, c1 and constant k2,
  then v_D = k̃2 exp(−c2 (t − d1)) for t > d1, until the episode ends, with
  k̃2 = v(0) + k2 T1 and k2 = [q* − q(0) − v(0) d1 − v(0)/c2] / [A + T1/c2], so that
  q_D → q* (the upright posture) as t → ∞. Parameters [d1, c1, c2, K_P, K_D]: 1 + 4n
  (9 for the 2-link, 17 for the 4-link).

The integrals of tanh are log-cosh terms; :func:`log_cosh` is stable for all arguments.

Choices where the texts are silent or ambiguous
-----------------------------------------------
* **m1's exponent** (spec part 3 §5 A1): the literal reading exp(−6 o1 t/d1) is the default
  (``rise_form="literal"``); ``rise_form="offset"`` is the alternative exp(o1 − 6 t/d1), i.e.
  u = a1 tanh(3x − o1/2), in which o1 is a time offset (u(0) = −a1 tanh(o1/2)).
* **m2/m4's height**: the thesis says m2 and m4 "always start with the last torque u_t", and
  that a2 is "determined by u_t". Literally a2 := u_t gives u(0) = u_t tanh(o2/2) ≠ u_t. The
  default ``fall_height="continuous"`` takes a2 := u_t / tanh(o2/2), so the first torque is
  exactly u_t (computed as u_t tanh(o2 (1 − x)/2)/tanh(o2/2), whose limit u_t (1 − x) for
  o2 → 0 is used near 0); ``fall_height="literal"`` is a2 := u_t.
* **m4's sign**: "m3 and m4 resemble m1 and m2 except for a negative sign". For m3 the sign
  multiplies the profile; for m4 it is carried by u_t (< 0 after m3): negating again would
  make the torque jump from u_t to −u_t, against "start with the last torque". m4 is
  therefore m2's formula; the two differ in their place in the peak order.
* u_t is the last *applied* torque (after clipping to the task's bounds); it is 0 before the
  first template.
* Phases are clipped, x = clip(t/d, 0, 1), and durations below 10⁻⁶ s count as 10⁻⁶ s, so
  no parameter value makes a template divide by zero (NaN parameters still give NaN
  torques, which the executor reports as a non-finite episode).
* **Allowed set** (spec part 3 §5 A2): A(start) = {m0}; after m0, m2 or m4 (a peak boundary)
  the next peak template or m5, i.e. m0 → {m3, m5}, m4 → {m1, m5}, m2 → {m3, m5}; after a
  rising half only its falling half, m3 → {m4}, m1 → {m2}; nothing after m5 (the episode
  ends). ``balance_mid_peak=True`` also allows m5 after m1 and m3.
* Templates read q = o[:n], q̇ = o[n:2n] of the task's observation o (mpjax's tasks lay out
  [q, q̇, …]; the pendulum's angle is wrapped to [−π, π), so m5's set-point 0 is upright).
* m5's duration is ``balance_duration`` = 20 s, cut by the episode end (the swing-up tasks'
  horizons are shorter); it is *terminal*: when it completes the episode ends.
* **Set-point of Ch. 10's m1** (spec part 4 §6 item 4): absolute, q(0) + ∫ v_D = p1 ("drives
  the robot to a set-point"). m2's target q* is 0 in mpjax's joint coordinates: the 4-link
  model's arm joint has its offset π built in (q = 0 is the thesis' φ4 = π), so the thesis'
  "φ_i = 0, φ4 = π" is q* = 0 here; ``VelocityTemplateConfig.target`` overrides it.
* The velocity constants are evaluated in an equivalent normalised form: with the switch
  velocity w = v_D(d1) = v(0) + k1 T1, the shapes tanh(z x)/tanh(z) and
  ln cosh(z x)/(z tanh z) (z = 3c) have the finite limits x and x²/2 for c → 0, so a slope
  of 0 is allowed (the profile becomes linear); the profiles are even in c. A negative
  decay rate c2 of m2 is treated as 0 (no decay).
* Ch. 10's m1 runs d1 + d2 (after which q_D = p1, v_D = 0 are held), m2 until the episode
  ends; the Ch. 10 library allows m1 then m2 (start → {m1}, m1 → {m2}).

Template interface
------------------
A template is a hashable config with ``name``, ``n_joints``, ``n_params`` (k_p),
``terminal`` (its completion ends the episode), ``reads_state``, ``from_vector(w)`` (its
Params pytree, whose ``to_vector()`` inverts it), ``duration(w)`` (seconds, ∞ for "until the
episode ends") and ``action(w, t, obs, start_obs, start_action) -> (n,)``. A
:class:`TemplateLibrary` is a static tuple of templates plus the table of A(σ_k); any
library runs through the SMDP executor (:mod:`mpjax.primitives.smdp`), which this module
does not import (it builds on the templates).

The templates of this module declare only the shapes of their Params (``params_spec``); the
flat vector w is that pytree raveled by the one parameter-vector utility (:mod:`mpjax.params`,
DESIGN.md rule 13): the fields in declaration order, each row-major, so the orders listed
above are the Params' field orders. ``template.layout(dtype)`` is the
:class:`~mpjax.params.Layout`, built once per (template, dtype) from ``ShapeDtypeStruct`` leaves;
``from_vector`` is its ``unravel`` and k_p its size.

References
----------
G. Neumann, W. Maass, J. Peters. Learning complex motions by sequencing simpler motion
templates. ICML 2009 (thesis Ch. 7, Table 7.1). G. Neumann. Variational inference for policy
search in changing situations. ICML 2011 (thesis Ch. 10 and its appendix "Motion templates
used for balancing"). G. Neumann, PhD thesis, TU Graz 2012, §5.2.3.
"""

from __future__ import annotations

import abc
import functools
import math
from collections.abc import Callable
from typing import Any, ClassVar, Generic, TypeVar

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike, DTypeLike

from mpjax._checks import check_choice, check_int
from mpjax._struct import config_dataclass, pytree_dataclass
from mpjax.params import Layout, ravel
from mpjax.params import layout as tree_layout

START = -1  # "previous template" before the first decision
M0, M1, M2, M3, M4, M5 = range(6)  # indices of the Ch. 7 torque library
RISE_FORMS = ("literal", "offset")
FALL_HEIGHTS = ("continuous", "literal")
ROLES = ("first", "rise", "fall")

_MIN_DURATION = 1e-6  # s; shorter durations count as this (no division by zero)
_SERIES_BELOW = 1e-3  # |z| below which tanh/log-cosh ratios use their series


def _check_vector(name: str, w: ArrayLike, size: int) -> jax.Array:
    w = jnp.asarray(w)
    if w.shape != (size,):
        raise ValueError(f"{name} must be a parameter vector of shape ({size},); got {w.shape}")
    return w


# ---------------------------------------------------------------------------------------
# Parameter vectors: every template's w is its Params pytree raveled (mpjax.params)


class _TemplateParams:
    """Base of the templates' Params pytrees: w = the fields raveled in declaration order."""

    def to_vector(self) -> jax.Array:
        """(k_p,) w: the fields in declaration order, each row-major (:func:`mpjax.params.ravel`)."""
        return ravel(self)


_P = TypeVar("_P", bound=_TemplateParams)


def _spec(make: Callable[..., _P], dtype: DTypeLike, **shapes: tuple[int, ...]) -> _P:
    """A Params pytree whose leaves are ``jax.ShapeDtypeStruct`` (the template of a layout; nothing allocated)."""
    # Any: the Params fields are typed jax.Array; a layout is built from shape-only leaves
    leaves: dict[str, Any] = {name: jax.ShapeDtypeStruct(shape, dtype) for name, shape in shapes.items()}
    return make(**leaves)


class _Template(abc.ABC, Generic[_P]):
    """What every template of this module shares: its parameter layout and the n_joints check.

    A template declares ``params_spec(dtype)``, its Params pytree of ``ShapeDtypeStruct`` leaves;
    the flat vector w (k_p,) is that pytree raveled (:mod:`mpjax.params`), its layout built once
    per (template, dtype).
    """

    name: str
    n_joints: int

    def __post_init__(self) -> None:
        check_int(f"{type(self).__name__}.n_joints", self.n_joints, 1)

    @abc.abstractmethod
    def params_spec(self, dtype: DTypeLike) -> _P:
        """The template's Params with ``jax.ShapeDtypeStruct`` leaves of ``dtype``."""

    def layout(self, dtype: DTypeLike = jnp.float32) -> Layout:
        """The :class:`~mpjax.params.Layout` of w (k_p,) for parameters of ``dtype`` (cached)."""
        return _template_layout(self, np.dtype(dtype))

    @property
    def n_params(self) -> int:
        """k_p, the length of w."""
        return self.layout().size

    def from_vector(self, w: ArrayLike) -> _P:
        """The Params of the flat vector w (k_p,) (the layout of :meth:`to_vector`; leaves of w's dtype)."""
        w = _check_vector(f"{self.name} parameters", w, self.n_params)
        return self.layout(w.dtype).unravel(w)


@functools.cache
def _template_layout(template: _Template, dtype: np.dtype) -> Layout:
    return tree_layout(template.params_spec(dtype))


# ---------------------------------------------------------------------------------------
# Stable elementary functions


def log_cosh(x: ArrayLike) -> jax.Array:
    """ln cosh x, accurate and finite for every x (any shape).

    ln cosh x = ln(1 + 2 sinh²(x/2)) for |x| < 1 (no cancellation near 0) and
    |x| + ln(1 + e^{−2|x|}) − ln 2 beyond (no overflow of cosh).
    """
    x = jnp.asarray(x)
    ax = jnp.abs(x)
    small = ax < 1
    xs = jnp.where(small, x, jnp.zeros_like(x))
    xl = jnp.where(small, jnp.ones_like(x), ax)
    near = jnp.log1p(2 * jnp.sinh(0.5 * xs) ** 2)
    far = xl + jnp.log1p(jnp.exp(-2 * xl)) - math.log(2.0)
    return jnp.where(small, near, far)


def _tanh_ratio(z: jax.Array, y: jax.Array | float) -> jax.Array:
    """tanh(z y) / tanh(z), with its limit y (1 + z²(1 − y²)/3) for small |z|."""
    small = jnp.abs(z) < _SERIES_BELOW
    zs = jnp.where(small, jnp.ones_like(z), z)
    direct = jnp.tanh(zs * y) / jnp.tanh(zs)
    series = y * (1 + z**2 * (1 - y**2) / 3)
    return jnp.where(small, series, direct)


def _log_cosh_ratio(z: jax.Array, y: jax.Array | float) -> jax.Array:
    """ln cosh(z y) / (z tanh z) = ∫₀^y tanh(z s)/tanh(z) ds, limit y²/2 for small |z|."""
    small = jnp.abs(z) < _SERIES_BELOW
    zs = jnp.where(small, jnp.ones_like(z), z)
    direct = log_cosh(zs * y) / (zs * jnp.tanh(zs))
    series = 0.5 * y**2 * (1 + z**2 * (1.0 / 3 - y**2 / 6))
    return jnp.where(small, series, direct)


def _phase(t: ArrayLike, d: ArrayLike) -> jax.Array:
    """x = clip(t/d, 0, 1) with d ≥ 10⁻⁶ s."""
    return jnp.clip(t / jnp.maximum(d, _MIN_DURATION), 0, 1)


def _joint_state(obs: jax.Array, n: int) -> tuple[jax.Array, jax.Array]:
    return obs[:n], obs[n : 2 * n]


# ---------------------------------------------------------------------------------------
# Ch. 7: sigmoid torque profiles (thesis Table 7.1)


def first_torque(a: jax.Array, o: jax.Array, d: ArrayLike, t: ArrayLike) -> jax.Array:
    """m0: u = a (1 − 2/(1 + exp(o − o t/d))) = a tanh(o/2 · (1 − t/d)) (thesis Table 7.1).

    Args:
      a: (n,) heights; o: (n,) steepness/offsets; d: () duration (s); t: () time (s).

    Returns:
      (n,) torques.
    """
    return a * jnp.tanh(0.5 * o * (1 - _phase(t, d)))  # Table 7.1, m0


def rise_torque(a: jax.Array, o: jax.Array, d: ArrayLike, t: ArrayLike, form: str = "literal") -> jax.Array:
    """m1 (m3 = −m1): rising half of a peak (thesis Table 7.1; spec part 3 §5 A1).

    ``form="literal"``: u = a (2/(1 + exp(−6 o t/d)) − 1) = a tanh(3 o t/d);
    ``form="offset"``: u = a (2/(1 + exp(o − 6 t/d)) − 1) = a tanh(3 t/d − o/2).

    Args:
      a: (n,) heights; o: (n,); d: () duration (s); t: () time (s); form: see above.

    Returns:
      (n,) torques.
    """
    check_choice("form", form, RISE_FORMS)
    x = _phase(t, d)
    if form == "literal":
        return a * jnp.tanh(3 * o * x)  # Table 7.1, m1 (literal reading)
    return a * jnp.tanh(3 * x - 0.5 * o)  # Table 7.1, m1 (time-offset reading)


def fall_torque(u_last: jax.Array, o: jax.Array, d: ArrayLike, t: ArrayLike, height: str = "continuous") -> jax.Array:
    """m2 (and m4): falling half of a peak, u = a2 tanh(o/2 · (1 − t/d)) (thesis Table 7.1).

    ``height="continuous"``: a2 = u_t / tanh(o/2), so u(0) = u_t exactly (the limit for
    o → 0 is u_t (1 − t/d)); ``height="literal"``: a2 = u_t.

    Args:
      u_last: (n,) u_t, the last torque of the previous template; o: (n,); d: () duration
        (s); t: () time (s); height: see above.

    Returns:
      (n,) torques.
    """
    check_choice("height", height, FALL_HEIGHTS)
    y = 1 - _phase(t, d)
    if height == "continuous":
        return u_last * _tanh_ratio(0.5 * o, y)  # Table 7.1, m2 with a2 tanh(o2/2) = u_t
    return u_last * jnp.tanh(0.5 * o * y)  # Table 7.1, m2 with a2 = u_t


def balancer_torque(k1: jax.Array, k2: jax.Array, q: jax.Array, qd: jax.Array) -> jax.Array:
    """m5: u = −K1 q − K2 q̇ (thesis Table 7.1, "−k1 w − k2 w′").

    Args:
      k1, k2: (n, n) gain matrices; q, qd: (n,) joint positions and velocities.

    Returns:
      (n,) torques.
    """
    return -k1 @ q - k2 @ qd


@pytree_dataclass
class PeakParams(_TemplateParams):
    """Parameters of m0, m1, m3: heights ``a`` (n,), offsets ``o`` (n,), duration ``d`` () s; w (2n + 1,) [a, o, d]."""

    a: jax.Array
    o: jax.Array
    d: jax.Array


@pytree_dataclass
class FallParams(_TemplateParams):
    """Parameters of m2, m4: offsets ``o`` (n,) and duration ``d`` () s (the height is u_t); w (n + 1,) [o, d]."""

    o: jax.Array
    d: jax.Array


@pytree_dataclass
class GainParams(_TemplateParams):
    """Parameters of m5: gain matrices ``k1``, ``k2`` (n, n); w (2n²,) [K1 row-major, K2 row-major]."""

    k1: jax.Array
    k2: jax.Array


@config_dataclass
class SigmoidTemplate(_Template[PeakParams | FallParams]):
    """A Ch. 7 half-peak torque template (m0–m4).

    Attributes:
      name: e.g. ``"m3"``.
      role: ``"first"`` (m0), ``"rise"`` (m1, m3) or ``"fall"`` (m2, m4).
      sign: +1 or −1 (m3); multiplies the rising profile (the fall's sign is carried by u_t).
      n_joints: n.
      rise_form: ``"literal"`` or ``"offset"`` (see :func:`rise_torque`).
      fall_height: ``"continuous"`` or ``"literal"`` (see :func:`fall_torque`).
    """

    name: str
    role: str
    sign: float = 1.0
    n_joints: int = 1
    rise_form: str = "literal"
    fall_height: str = "continuous"

    terminal: ClassVar[bool] = False
    reads_state: ClassVar[bool] = False

    def __post_init__(self) -> None:
        super().__post_init__()
        check_choice("SigmoidTemplate.role", self.role, ROLES)
        check_choice("SigmoidTemplate.sign", self.sign, (1.0, -1.0))
        check_choice("SigmoidTemplate.rise_form", self.rise_form, RISE_FORMS)
        check_choice("SigmoidTemplate.fall_height", self.fall_height, FALL_HEIGHTS)

    def params_spec(self, dtype: DTypeLike) -> PeakParams | FallParams:
        """:class:`FallParams` (m2, m4) or :class:`PeakParams` (m0, m1, m3) of ``ShapeDtypeStruct`` leaves."""
        n = (self.n_joints,)
        if self.role == "fall":
            return _spec(FallParams, dtype, o=n, d=())
        return _spec(PeakParams, dtype, a=n, o=n, d=())

    def duration(self, w: jax.Array) -> jax.Array:
        """() seconds: the parameter d."""
        return self.from_vector(w).d

    def action(
        self, w: jax.Array, t: ArrayLike, obs: jax.Array, start_obs: jax.Array, start_action: jax.Array
    ) -> jax.Array:
        """The template's torque (the executor clips it to the task's bounds).

        Args:
          w: (k_p,) parameter vector.
          t: () seconds since the template started.
          obs: (O,) current observation [q, q̇, …].
          start_obs: (O,) observation when the template started (q(0), v(0)).
          start_action: (n,) u_t, the last torque before the template started.

        Returns:
          (n,) torque.
        """
        p = self.from_vector(w)
        if isinstance(p, FallParams):  # role "fall"
            return fall_torque(start_action, p.o, p.d, t, self.fall_height)
        if self.role == "first":
            return first_torque(p.a, p.o, p.d, t)
        return self.sign * rise_torque(p.a, p.o, p.d, t, self.rise_form)


@config_dataclass
class BalancerTemplate(_Template[GainParams]):
    """Ch. 7's m5: the PD balancer u = −K1 q − K2 q̇ for ``balance_duration`` seconds (terminal).

    Attributes:
      name: ``"m5"``.
      n_joints: n.
      balance_duration: seconds it runs (20 s in the thesis), cut by the episode end.
    """

    name: str = "m5"
    n_joints: int = 1
    balance_duration: float = 20.0

    terminal: ClassVar[bool] = True
    reads_state: ClassVar[bool] = True

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.balance_duration > 0:
            raise ValueError(f"balance_duration={self.balance_duration!r} must be > 0 (seconds)")

    def params_spec(self, dtype: DTypeLike) -> GainParams:
        """:class:`GainParams` of ``ShapeDtypeStruct`` leaves."""
        n = self.n_joints
        return _spec(GainParams, dtype, k1=(n, n), k2=(n, n))

    def duration(self, w: jax.Array) -> jax.Array:
        """() seconds: ``balance_duration``."""
        return jnp.asarray(self.balance_duration, w.dtype)

    def action(
        self, w: jax.Array, t: ArrayLike, obs: jax.Array, start_obs: jax.Array, start_action: jax.Array
    ) -> jax.Array:
        """(n,) −K1 q − K2 q̇ from ``obs`` (arguments as :meth:`SigmoidTemplate.action`)."""
        p = self.from_vector(w)
        q, qd = _joint_state(obs, self.n_joints)
        return balancer_torque(p.k1, p.k2, q, qd)


@pytree_dataclass
class SetPointParams(_TemplateParams):
    """Parameters of Ch. 7 §7.8.3's m1: gains ``k1``, ``k2`` (n, n), set-point ``p`` (n,), duration ``d`` () s;
    w (2n² + n + 1,) [K1 row-major, K2 row-major, p, d]."""

    k1: jax.Array
    k2: jax.Array
    p: jax.Array
    d: jax.Array


@config_dataclass
class SetPointTemplate(_Template[SetPointParams]):
    """Ch. 7 §7.8.3's m1 (push recovery): the linear controller u = K1 (p − q) − K2 q̇ towards a
    set-point p for a duration d (8 gains + 2 set-points + 1 duration = 11 parameters for the
    2-link). With p = 0 it is the balancer m0 (:class:`BalancerTemplate`).

    Attributes:
      name: ``"m1"``.
      n_joints: n.
    """

    name: str = "m1"
    n_joints: int = 2

    terminal: ClassVar[bool] = False
    reads_state: ClassVar[bool] = True

    def params_spec(self, dtype: DTypeLike) -> SetPointParams:
        """:class:`SetPointParams` of ``ShapeDtypeStruct`` leaves."""
        n = self.n_joints
        return _spec(SetPointParams, dtype, k1=(n, n), k2=(n, n), p=(n,), d=())

    def duration(self, w: jax.Array) -> jax.Array:
        """() seconds: the parameter d."""
        return self.from_vector(w).d

    def action(
        self, w: jax.Array, t: ArrayLike, obs: jax.Array, start_obs: jax.Array, start_action: jax.Array
    ) -> jax.Array:
        """(n,) K1 (p − q) − K2 q̇ from ``obs`` (arguments as :meth:`SigmoidTemplate.action`)."""
        par = self.from_vector(w)
        q, qd = _joint_state(obs, self.n_joints)
        return par.k1 @ (par.p - q) - par.k2 @ qd


# ---------------------------------------------------------------------------------------
# Ch. 10: velocity profiles tracked by PD control (thesis Ch. 10 appendix)


@pytree_dataclass
class ApproachParams(_TemplateParams):
    """Parameters of Ch. 10's m1. ``d1``, ``d2`` () s shared; ``c1``, ``c2``, ``p1``, ``kp``, ``kd`` (n,);
    w (2 + 5n,) [d1, d2, c1, c2, p1, kp, kd]."""

    d1: jax.Array
    d2: jax.Array
    c1: jax.Array
    c2: jax.Array
    p1: jax.Array
    kp: jax.Array
    kd: jax.Array


@pytree_dataclass
class StabilizeParams(_TemplateParams):
    """Parameters of Ch. 10's m2. ``d1`` () s; ``c1``, ``c2``, ``kp``, ``kd`` (n,); w (1 + 4n,) [d1, c1, c2, kp, kd]."""

    d1: jax.Array
    c1: jax.Array
    c2: jax.Array
    kp: jax.Array
    kd: jax.Array


def _acceleration(
    q0: jax.Array, v0: jax.Array, w: jax.Array, d1: jax.Array, c1: jax.Array, t: ArrayLike
) -> tuple[jax.Array, jax.Array]:
    """The shared acceleration phase from v(0) to w = v_D(d1): (q_D, v_D) (n,) each, t ≤ d1."""
    x = _phase(t, d1)
    z1 = 3 * c1
    v = v0 + (w - v0) * _tanh_ratio(z1, x)  # = v(0) + k1 tanh(3 c1 t/d1), k1 = (w − v0)/T1
    q = q0 + v0 * (x * d1) + (w - v0) * d1 * _log_cosh_ratio(z1, x)  # ∫ tanh = ln cosh
    return q, v


def approach_switch_velocity(p: ApproachParams, q0: jax.Array, v0: jax.Array) -> jax.Array:
    """w = v_D(d1) (n,) of m1, fixed by q(0) + ∫₀^{d1+d2} v_D = p1 (the absolute set-point).

    With A′ = A/T1 = d1 ln cosh(3c1)/(3c1 T1) and B′ = B/T2:
    (w − v0) A′ + w B′ = p1 − q0 − v0 d1.
    """
    d1, d2 = jnp.maximum(p.d1, _MIN_DURATION), jnp.maximum(p.d2, _MIN_DURATION)
    a_ = d1 * _log_cosh_ratio(3 * p.c1, 1.0)
    b_ = d2 * _log_cosh_ratio(3 * p.c2, 1.0)
    return (p.p1 - q0 - v0 * d1 + v0 * a_) / (a_ + b_)


def approach_constants(p: ApproachParams, q0: jax.Array, v0: jax.Array) -> tuple[jax.Array, jax.Array]:
    """The thesis' constants (k1, k̃1) (n,) each of m1: k1 = (w − v0)/tanh(3c1), k̃1 = −w/tanh(3c2).

    (Infinite for a slope c = 0, where the profile is the finite linear limit.)
    """
    w = approach_switch_velocity(p, q0, v0)
    return (w - v0) / jnp.tanh(3 * p.c1), -w / jnp.tanh(3 * p.c2)


def approach_profile(p: ApproachParams, q0: jax.Array, v0: jax.Array, t: ArrayLike) -> tuple[jax.Array, jax.Array]:
    """Desired position and velocity of Ch. 10's m1 at time t since its start.

    Args:
      p: :class:`ApproachParams` (d1, d2 (); the rest (n,)).
      q0, v0: (n,) joint positions and velocities at the start.
      t: () seconds.

    Returns:
      ``(q_D (n,), v_D (n,))``; for t ≥ d1 + d2 they stay at (p1, 0).
    """
    d1, d2 = jnp.maximum(p.d1, _MIN_DURATION), jnp.maximum(p.d2, _MIN_DURATION)
    w = approach_switch_velocity(p, q0, v0)
    q_acc, v_acc = _acceleration(q0, v0, w, d1, p.c1, t)
    y = 1 - _phase(t - d1, d2)  # 1 − (t − d1)/d2
    z2 = 3 * p.c2
    v_dec = w * _tanh_ratio(z2, y)  # = −k̃1 tanh(3 c2 (1 − (t − d1)/d2)), k̃1 = −w/T2
    q_d1 = q0 + v0 * d1 + (w - v0) * d1 * _log_cosh_ratio(3 * p.c1, 1.0)
    q_dec = q_d1 + w * d2 * (_log_cosh_ratio(z2, 1.0) - _log_cosh_ratio(z2, y))
    accelerating = t < d1
    return jnp.where(accelerating, q_acc, q_dec), jnp.where(accelerating, v_acc, v_dec)


def stabilize_switch_velocity(p: StabilizeParams, q0: jax.Array, v0: jax.Array, target: jax.Array) -> jax.Array:
    """w = v_D(d1) = k̃2 (n,) of m2, fixed by q_D(∞) = q*: (w − v0) A′ + w/c2 = q* − q0 − v0 d1."""
    d1 = jnp.maximum(p.d1, _MIN_DURATION)
    c2 = jnp.maximum(p.c2, 0)
    a_ = d1 * _log_cosh_ratio(3 * p.c1, 1.0)
    return c2 * (target - q0 - v0 * d1 + v0 * a_) / (1 + c2 * a_)


def stabilize_constants(
    p: StabilizeParams, q0: jax.Array, v0: jax.Array, target: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """The thesis' constants (k2, k̃2) (n,) each of m2: k2 = (k̃2 − v0)/tanh(3c1), k̃2 = w."""
    w = stabilize_switch_velocity(p, q0, v0, target)
    return (w - v0) / jnp.tanh(3 * p.c1), w


def stabilize_profile(
    p: StabilizeParams, q0: jax.Array, v0: jax.Array, target: jax.Array, t: ArrayLike
) -> tuple[jax.Array, jax.Array]:
    """Desired position and velocity of Ch. 10's m2 at time t since its start.

    Args:
      p: :class:`StabilizeParams` (d1 (); the rest (n,)).
      q0, v0: (n,) joint positions and velocities at the start.
      target: (n,) q*, the upright posture.
      t: () seconds.

    Returns:
      ``(q_D (n,), v_D (n,))``, q_D → q* as t → ∞ for c2 > 0.
    """
    d1 = jnp.maximum(p.d1, _MIN_DURATION)
    c2 = jnp.maximum(p.c2, 0)
    w = stabilize_switch_velocity(p, q0, v0, target)
    q_acc, v_acc = _acceleration(q0, v0, w, d1, p.c1, t)
    s = jnp.maximum(t - d1, 0)
    decay = jnp.exp(-c2 * s)
    positive = c2 > 0
    integral = jnp.where(positive, -jnp.expm1(-c2 * s) / jnp.where(positive, c2, 1), s)  # ∫₀ˢ e^{−c2 s′} ds′
    q_d1 = q0 + v0 * d1 + (w - v0) * d1 * _log_cosh_ratio(3 * p.c1, 1.0)
    q_dec = q_d1 + w * integral
    v_dec = w * decay  # Ch. 10 appendix: v_D = k̃2 exp(−c2 (t − d1))
    accelerating = t < d1
    return jnp.where(accelerating, q_acc, q_dec), jnp.where(accelerating, v_acc, v_dec)


def track(q_d: jax.Array, v_d: jax.Array, q: jax.Array, qd: jax.Array, kp: jax.Array, kd: jax.Array) -> jax.Array:
    """u = K_P (q_D − q) + K_D (v_D − q̇) with diagonal gains; all (n,)."""
    return kp * (q_d - q) + kd * (v_d - qd)


@config_dataclass
class ApproachTemplate(_Template[ApproachParams]):
    """Ch. 10's m1: drive each joint to the set-point p1 in d1 + d2 seconds, PD-tracked."""

    name: str = "m1"
    n_joints: int = 2

    terminal: ClassVar[bool] = False
    reads_state: ClassVar[bool] = True

    def params_spec(self, dtype: DTypeLike) -> ApproachParams:
        """:class:`ApproachParams` of ``ShapeDtypeStruct`` leaves."""
        n = (self.n_joints,)
        return _spec(ApproachParams, dtype, d1=(), d2=(), c1=n, c2=n, p1=n, kp=n, kd=n)

    def duration(self, w: jax.Array) -> jax.Array:
        """() seconds: d1 + d2."""
        p = self.from_vector(w)
        return jnp.maximum(p.d1, 0) + jnp.maximum(p.d2, 0)

    def action(
        self, w: jax.Array, t: ArrayLike, obs: jax.Array, start_obs: jax.Array, start_action: jax.Array
    ) -> jax.Array:
        """(n,) PD torque tracking m1's (q_D, v_D) (arguments as :meth:`SigmoidTemplate.action`)."""
        p = self.from_vector(w)
        q0, v0 = _joint_state(start_obs, self.n_joints)
        q_d, v_d = approach_profile(p, q0, v0, t)
        q, qd = _joint_state(obs, self.n_joints)
        return track(q_d, v_d, q, qd, p.kp, p.kd)


@config_dataclass
class StabilizeTemplate(_Template[StabilizeParams]):
    """Ch. 10's m2: return to the upright posture ``target`` and stay, PD-tracked (terminal).

    Attributes:
      name: ``"m2"``.
      n_joints: n.
      target: q* (n,) as a tuple, or None for zeros (upright in mpjax's joint coordinates).
    """

    name: str = "m2"
    n_joints: int = 2
    target: tuple[float, ...] | None = None

    terminal: ClassVar[bool] = True
    reads_state: ClassVar[bool] = True

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.target is not None and len(self.target) != self.n_joints:
            raise ValueError(f"target={self.target!r} must have n_joints={self.n_joints} entries (or be None)")

    def params_spec(self, dtype: DTypeLike) -> StabilizeParams:
        """:class:`StabilizeParams` of ``ShapeDtypeStruct`` leaves."""
        n = (self.n_joints,)
        return _spec(StabilizeParams, dtype, d1=(), c1=n, c2=n, kp=n, kd=n)

    def target_array(self, dtype: DTypeLike) -> jax.Array:
        """(n,) q*."""
        return jnp.zeros((self.n_joints,), dtype) if self.target is None else jnp.asarray(self.target, dtype)

    def duration(self, w: jax.Array) -> jax.Array:
        """() seconds: ∞, m2 runs until the episode ends."""
        return jnp.asarray(jnp.inf, w.dtype)

    def action(
        self, w: jax.Array, t: ArrayLike, obs: jax.Array, start_obs: jax.Array, start_action: jax.Array
    ) -> jax.Array:
        """(n,) PD torque tracking m2's (q_D, v_D) (arguments as :meth:`SigmoidTemplate.action`)."""
        p = self.from_vector(w)
        q0, v0 = _joint_state(start_obs, self.n_joints)
        q_d, v_d = stabilize_profile(p, q0, v0, self.target_array(w.dtype), t)
        q, qd = _joint_state(obs, self.n_joints)
        return track(q_d, v_d, q, qd, p.kp, p.kd)


def to_vector(params: Any) -> jax.Array:
    """The flat parameter vector w (k_p,) of a template's Params (for policy search): the fields raveled."""
    if not isinstance(params, _TemplateParams):
        raise ValueError(f"params of type {type(params).__name__} are not motion-template parameters")
    return params.to_vector()


def from_vector(template: Any, w: ArrayLike) -> Any:
    """The Params of ``template`` from the flat vector ``w`` (k_p,)."""
    return template.from_vector(w)


# ---------------------------------------------------------------------------------------
# Libraries and the allowed-set rule A(σ_k)


@config_dataclass
class TemplateLibrary:
    """A static tuple of templates and the allowed-set rule A(σ_k).

    Attributes:
      templates: P template objects (hashable configs with ``name``, ``n_joints``,
        ``n_params``, ``terminal``, ``reads_state``, ``duration(w)`` and
        ``action(w, t, obs, start_obs, start_action)``).
      allowed: (P + 1) rows of P booleans: row 0 is A at the first decision, row p + 1 the
        allowed set after template p.
    """

    templates: tuple
    allowed: tuple

    def __post_init__(self) -> None:
        if not self.templates:
            raise ValueError("templates must be a non-empty tuple of motion templates")
        joints = {tpl.n_joints for tpl in self.templates}
        if len(joints) != 1:
            raise ValueError(f"templates must share one n_joints; got {sorted(joints)}")
        p = len(self.templates)
        if len(self.allowed) != p + 1 or any(len(row) != p for row in self.allowed):
            raise ValueError(f"allowed must be {p + 1} rows of {p} booleans (start row, then one per template)")

    @property
    def n_templates(self) -> int:
        return len(self.templates)

    @property
    def n_joints(self) -> int:
        return self.templates[0].n_joints

    @property
    def n_params(self) -> int:
        """W, the size of the padded parameter vector."""
        return max(tpl.n_params for tpl in self.templates)

    @property
    def param_sizes(self) -> tuple[int, ...]:
        return tuple(tpl.n_params for tpl in self.templates)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(tpl.name for tpl in self.templates)

    def index(self, name: str) -> int:
        """The index of the template called ``name``."""
        check_choice("name", name, self.names)
        return self.names.index(name)

    def pad(self, index: int, w: ArrayLike) -> jax.Array:
        """Template ``index``'s vector (k_p,) padded with zeros to (W,)."""
        check_choice("index", index, tuple(range(self.n_templates)))
        w = _check_vector(f"{self.names[index]} parameters", w, self.templates[index].n_params)
        return jnp.concatenate([w, jnp.zeros((self.n_params - w.shape[0],), w.dtype)])

    def allowed_mask(self, prev: ArrayLike) -> jax.Array:
        """(P,) bool, A(σ_k) after template ``prev`` () int (``START`` = −1 before the first)."""
        return allowed_mask(self, prev)


def allowed_mask(library: TemplateLibrary, prev: ArrayLike) -> jax.Array:
    """(P,) bool: the templates allowed after template ``prev`` (() int; −1 = first decision).

    Jittable: ``prev`` may be traced; values outside [−1, P) give an empty set.
    """
    table = jnp.asarray(np.asarray(library.allowed, bool))
    prev = jnp.asarray(prev, jnp.int32)
    inside = (prev >= START) & (prev < library.n_templates)
    return table[jnp.clip(prev + 1, 0, library.n_templates)] & inside


@config_dataclass
class TorqueTemplateConfig:
    """The Ch. 7 swing-up library m0–m5.

    Attributes:
      n_joints: 1 (pendulum) or more (2-link swing-up: per-joint a, o; shared d).
      rise_form: m1/m3 reading, ``"literal"`` or ``"offset"``.
      fall_height: m2/m4 height, ``"continuous"`` (a2 tanh(o2/2) = u_t) or ``"literal"`` (a2 = u_t).
      balance_duration: m5's duration (s).
      balance_mid_peak: also allow m5 after a rising half (m1, m3).
    """

    n_joints: int = 1
    rise_form: str = "literal"
    fall_height: str = "continuous"
    balance_duration: float = 20.0
    balance_mid_peak: bool = False


def torque_allowed_table(balance_mid_peak: bool = False) -> tuple[tuple[bool, ...], ...]:
    """A(σ_k) of the Ch. 7 library as (7, 6) booleans: start → {m0}; m0 → {m3, m5};
    m3 → {m4}; m4 → {m1, m5}; m1 → {m2}; m2 → {m3, m5}; m5 → {} (thesis §7.5.1)."""
    nxt = {
        START: {M0},
        M0: {M3, M5},
        M3: {M4} | ({M5} if balance_mid_peak else set()),
        M4: {M1, M5},
        M1: {M2} | ({M5} if balance_mid_peak else set()),
        M2: {M3, M5},
        M5: set(),
    }
    return tuple(tuple(p in nxt[prev] for p in range(6)) for prev in range(START, 6))


def torque_templates(config: TorqueTemplateConfig | None = None) -> TemplateLibrary:
    """The Ch. 7 library (m0, m1, m2, m3, m4, m5 at indices 0–5) and its allowed-set rule
    (``config``: :class:`TorqueTemplateConfig`, its defaults when None)."""
    config = TorqueTemplateConfig() if config is None else config
    check_int("TorqueTemplateConfig.n_joints", config.n_joints, 1)

    def sigmoid(name: str, role: str, sign: float = 1.0) -> SigmoidTemplate:
        return SigmoidTemplate(name, role, sign, config.n_joints, config.rise_form, config.fall_height)

    templates = (
        sigmoid("m0", "first"),
        sigmoid("m1", "rise"),
        sigmoid("m2", "fall"),
        sigmoid("m3", "rise", -1.0),
        sigmoid("m4", "fall"),
        BalancerTemplate("m5", config.n_joints, config.balance_duration),
    )
    return TemplateLibrary(templates=templates, allowed=torque_allowed_table(config.balance_mid_peak))


def push_recovery_templates(n_joints: int = 2, hold_duration: float = 20.0) -> TemplateLibrary:
    """Ch. 7 §7.8.3's 2-link balancing library: m0 (index 0), the balancer that holds the upright
    posture (:class:`BalancerTemplate`, 2n² gains, terminal: it runs until the episode ends or
    ``hold_duration`` s), and m1 (index 1), a set-point controller with a duration
    (:class:`SetPointTemplate`). The choices are m0 directly, or m1 then m0: start → {m0, m1},
    m1 → {m0}, m0 → {}."""
    templates = (BalancerTemplate("m0", n_joints, hold_duration), SetPointTemplate("m1", n_joints))
    return TemplateLibrary(templates=templates, allowed=((True, True), (False, False), (True, False)))


@config_dataclass
class VelocityTemplateConfig:
    """The Ch. 10 balancing library m1 (index 0), m2 (index 1).

    Attributes:
      n_joints: 2 (``balance-2link``) or 4 (``balance-4link``).
      target: m2's upright posture q* (n,), None for zeros.
    """

    n_joints: int = 2
    target: tuple[float, ...] | None = None


def velocity_templates(config: VelocityTemplateConfig | None = None) -> TemplateLibrary:
    """The Ch. 10 library: m1 (set-point) then m2 (stabilise, until the episode ends)
    (``config``: :class:`VelocityTemplateConfig`, its defaults when None)."""
    config = VelocityTemplateConfig() if config is None else config
    target = None if config.target is None else tuple(float(x) for x in config.target)
    templates = (ApproachTemplate("m1", config.n_joints), StabilizeTemplate("m2", config.n_joints, target))
    return TemplateLibrary(templates=templates, allowed=((True, False), (False, True), (False, False)))


__all__ = [
    "M0",
    "M1",
    "M2",
    "M3",
    "M4",
    "M5",
    "START",
    "ApproachParams",
    "ApproachTemplate",
    "BalancerTemplate",
    "FallParams",
    "GainParams",
    "PeakParams",
    "SigmoidTemplate",
    "StabilizeParams",
    "StabilizeTemplate",
    "TemplateLibrary",
    "TorqueTemplateConfig",
    "VelocityTemplateConfig",
    "allowed_mask",
    "approach_constants",
    "approach_profile",
    "approach_switch_velocity",
    "balancer_torque",
    "fall_torque",
    "first_torque",
    "from_vector",
    "log_cosh",
    "rise_torque",
    "stabilize_constants",
    "stabilize_profile",
    "stabilize_switch_velocity",
    "to_vector",
    "torque_allowed_table",
    "torque_templates",
    "track",
    "velocity_templates",
]
