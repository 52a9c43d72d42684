"""Tasks ``balance-2link`` and ``balance-4link``: keep a pushed humanoid chain upright.

Both start upright (q = 0) and receive an impulse push at t = 0, which becomes an
instantaneous joint-velocity jump Δq̇ = M(q)⁻¹ J_pᵀ F (:mod:`mpjax.dynamics.nlink`). The
episode ends with a fall, i.e. as soon as a joint leaves its valid range; success is to
keep balance for T = 5 s. State x = [q, q̇] in chain order (ankle first); the context is
the push magnitude(s) F (N·s); observation [q, q̇, F]. Torques are clipped to the joint
limits; control noise ε ~ N(0, σ²) per joint is added after clipping (dynamics only) and
the noisy torque is clipped again, as a real actuator saturates.

``balance-2link`` (thesis Ch. 10 §10.5.1, model of Ch. 7): ankle and hip, 35 kg and 1 m per
link, ankle ±70, hip ±500 N·m, valid ankle ∈ [−0.4, 0.8], hip ∈ [−0.1, 1.6] rad. Push
F ~ U[0, 25] N·s (the multi-force setting; set ``push_low = push_high = 25`` for the single
force). Reward exactly as printed (Ch. 10):

    R(τ) = −2000 (T_f − 5)² − 0.01 Σ_t a_tᵀ a_t,   T_f the fall time (5 if balanced)

``balance-4link`` (thesis Ch. 8 §8.7.2): ankle, knee, hip, shoulder; 70 kg, 2 m; limits and
ranges of Table 8.6 / §8.7.2; push F = 25 N·s at the shoulder; noise σ = 10 N·m. Reward
= −C of eq. 8.6:

    C(τ) = 2·10³ (t_s − T)² + (x_{t_s} − x_r)ᵀ R_E (x_{t_s} − x_r) + Σ_{t ≤ t_s} u_tᵀ H_E u_t

with t_s the last time the robot had not fallen, x_{t_s} the last valid state, x_r the
upright posture at rest, R_E = diag(10³ per angle, 10 per velocity), H_E = 5·10⁻⁶ I.

``reward="ch7"`` (thesis Ch. 7 §7.5.2, spec part 3 §7.8.3, for the motion-template
experiments on ``balance-2link``): the quadratic reward of all Ch. 7 tasks on the 10 ms grid,
and a fall ends the episode with −10000 ("we assumed that the robot had fallen, i.e. a negative
reward of −10000 was given"):

    r_t = −dt·(c₁ |q_t|² + c₂ |u_t|²)  per step (q the joint angles, upright q = 0),
    −10000 once at a fall (leaving the joint range); nothing else at the end.

The text gives neither c₁ nor c₂. **Chosen** c₁ = 10, c₂ = 10⁻³ (``angle_weight``,
``torque_weight``; ``fall_weight`` = 10000; ``velocity_weight`` unused), so that the two
strategies are ranked as the text expects: with ankle ±70, hip ±500 N·m, a fast hip bend at
≈ 500 N·m for ≈ 0.3 s costs ≈ 10⁻³·500²·0.3 = 75 in torque, an ankle recovery at ≈ 70 N·m for
≈ 2 s ≈ 10⁻³·70²·2 ≈ 10, while the state term goes the other way round, ≈ 1 for the ankle
strategy's small lean (≈ 0.2–0.3 rad for ≈ 2 s) and ≈ 10 for a hip bend of ≈ 1 rad held ≈ 1 s.
So the ankle strategy is preferred wherever it can balance, the hip strategy where only it can,
and the −10000 of a fall dominates everything. The dt makes the per-step sum an integral (the
costs above are in N²·m²·s and rad²·s). These constants apply whatever ``n_links``; the push
distribution keeps the task's fields (the Ch. 7 experiments set ``push_low = push_high = F``),
and a fall is the task's termination, leaving the Ch. 10 joint ranges of
:func:`~mpjax.dynamics.nlink.two_link_balancer` (Ch. 7 prints the ankle range mirrored and the
hip's upper end 0.1 rad lower; override ``chain.joint_low``/``chain.joint_high`` to use them).

**Chosen** where the texts are silent: dt = 0.01 s (so 500 steps in 5 s); RK4 with one
sub-step for the 2-link and two for the 4-link (its light shank makes ±500 N·m bang-bang
torques stiff: against 10 sub-steps, one sub-step errs by 2·10⁻³ rad within 5 steps, two by
1·10⁻⁴); the fall time of Ch. 10 is the time the fall is detected (``length·dt``) while
Ch. 8's t_s is the last valid time (``(length − 1)·dt``); the 2-link push acts
horizontally at the upper link's centre of mass, 0.5 m above the hip (the texts give no
push point for the 2-link), along −x because that model's positive angles lean forward (see
``two_link_balancer``): there, as ``scripts/balance_feasibility.py`` measures, the ankle
strategy alone balances pushes up to 17.0 N·s, the 17.5 N·s boundary of Atkeson & Stephens
(2007) that Ch. 7 reproduces, while a push at the top of the upper link allows only 12.0 and
one at the hip 25.5. A saturated LQR balances up to 21.0 N·s there, so the thesis' F = 25 N·s
lies beyond both reference controllers (``tasks/experiments/_vip_balance.py`` reports what VIP
reaches). The 4-link push acts along +x at the shoulder. Ch. 10's torque sum has no dt in it;
with dt = 0.01 it has 500 terms (``torque_weight`` is a parameter for experiments that scale it).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from mpjax._checks import check_choice
from mpjax._struct import config_dataclass, pytree_dataclass, static_field
from mpjax.dynamics import nlink
from mpjax.task import AnalyticTask, TaskConfig, TaskEntry

REWARDS = ("ch10", "ch8", "ch7")


@config_dataclass
class BalanceConfig(TaskConfig):
    horizon: int = 500
    dt: float = 0.01
    n_links: int = 2
    push_links: tuple[int, ...] = (1,)
    reward: str = "ch10"

    def validate(self) -> None:
        super().validate()
        check_choice("n_links", self.n_links, (2, 4))
        check_choice("reward", self.reward, REWARDS)
        links = self.push_links
        if (
            not isinstance(links, tuple)
            or not links
            or any(isinstance(k, bool) or not isinstance(k, int) or not 0 <= k < self.n_links for k in links)
        ):
            raise ValueError(
                f"push_links={self.push_links!r} must be a non-empty tuple of link indices in [0, {self.n_links})"
            )


@pytree_dataclass
class BalanceParams:
    chain: nlink.ChainParams
    push_low: jax.Array  # (P,) N·s
    push_high: jax.Array  # (P,)
    push_distance: jax.Array  # (P,) along the pushed link, from its joint
    push_direction: jax.Array  # (P, 2) unit vectors
    control_noise_std: jax.Array
    torque_weight: jax.Array  # Ch. 10: 0.01; Ch. 8: H_E = 5e-6; Ch. 7: c₂ = 1e-3
    fall_weight: jax.Array  # Ch. 10: 2000; Ch. 8: 2e3; Ch. 7: the fall reward's magnitude, 1e4
    angle_weight: jax.Array  # Ch. 8 R_E (angles); Ch. 7: c₁ = 10
    velocity_weight: jax.Array  # Ch. 8 R_E (velocities); Ch. 7: unused (0)


def default_params(config: BalanceConfig) -> BalanceParams:
    dt = config.jnp_dtype
    c = lambda v: jnp.asarray(v, dt)  # noqa: E731
    n_push = len(config.push_links)
    if config.n_links == 2:
        chain = nlink.two_link_balancer(dt)
        push = dict(low=0.0, high=25.0, direction=(-1.0, 0.0), noise=0.0)
        weights = dict(torque=0.01, fall=2000.0, angle=0.0, velocity=0.0)
    else:
        chain = nlink.four_link_balancer(dt)
        push = dict(low=25.0, high=25.0, direction=(1.0, 0.0), noise=10.0)
        weights = dict(torque=5e-6, fall=2e3, angle=1e3, velocity=10.0)
    if config.reward == "ch7":  # chosen (module docstring)
        weights = dict(torque=1e-3, fall=1e4, angle=10.0, velocity=0.0)
    # 2-link: the pushed link's centre of mass; 4-link: the shoulder, the top of link 2
    ends = chain.com if config.n_links == 2 else chain.length
    distance = np.asarray(ends)[list(config.push_links)]
    return BalanceParams(
        chain=chain,
        push_low=c([push["low"]] * n_push),
        push_high=c([push["high"]] * n_push),
        push_distance=c(distance),
        push_direction=c([push["direction"]] * n_push),
        control_noise_std=c(push["noise"]),
        torque_weight=c(weights["torque"]),
        fall_weight=c(weights["fall"]),
        angle_weight=c(weights["angle"]),
        velocity_weight=c(weights["velocity"]),
    )


@pytree_dataclass
class Balance(AnalyticTask):
    config: BalanceConfig = static_field()
    params: BalanceParams

    @property
    def name(self):
        return f"balance-{self.config.n_links}link"

    @property
    def state_dim(self):
        return 2 * self.config.n_links

    @property
    def action_dim(self):
        return self.config.n_links

    @property
    def context_dim(self):
        return len(self.config.push_links)

    @property
    def action_low(self):
        return -self.params.chain.torque_limit

    @property
    def action_high(self):
        return self.params.chain.torque_limit

    def push_velocity(self, q: jax.Array, forces: jax.Array) -> jax.Array:
        """Δq̇ (n,) of the pushes with magnitudes ``forces`` (P,) at posture q (n,)."""
        p = self.params
        joint_impulse = sum(
            nlink.generalized_impulse(p.chain, q, link, p.push_distance[i], forces[i] * p.push_direction[i])
            for i, link in enumerate(self.config.push_links)
        )
        return nlink.velocity_jump(p.chain, q, joint_impulse)

    def initial(self, key):
        p, n = self.params, self.config.n_links
        forces = jax.random.uniform(key, p.push_low.shape, self.dtype, p.push_low, p.push_high)
        q = jnp.zeros((n,), self.dtype)
        return jnp.concatenate([q, self.push_velocity(q, forces)]), forces

    def derivative(self, x, u):
        return nlink.derivative(self.params.chain, x, u)

    def applied_control(self, key, u):
        p = self.params
        return nlink.clip_torque(p.chain, u + p.control_noise_std * jax.random.normal(key, u.shape, self.dtype))

    def outcome(self, state, u, x_next):
        p, n = self.params, self.config.n_links
        fallen = ~nlink.within_joint_limits(p.chain, x_next[:n])
        if self.config.reward == "ch7":
            q = state.x[:n]  # the pre-step state (the task protocol's r(s, a))
            reward = -self.config.dt * (p.angle_weight * (q**2).sum() + p.torque_weight * (u**2).sum())  # §7.5
            return reward, fallen
        reward = -p.torque_weight * (u**2).sum()  # Ch. 10: 0.01 Σ aᵀa; Ch. 8: Σ uᵀ H_E u
        return reward, fallen

    def terminal_reward(self, end):
        p, n, cfg = self.params, self.config.n_links, self.config
        duration = cfg.horizon * cfg.dt
        if cfg.reward == "ch7":
            return jnp.where(end.terminated, -p.fall_weight, jnp.zeros((), p.fall_weight.dtype))  # §7.5.2: −10000
        if cfg.reward == "ch10":
            fall_time = jnp.where(end.terminated, end.length * cfg.dt, duration)
            return -p.fall_weight * (fall_time - duration) ** 2  # thesis Ch. 10
        last_valid_time = jnp.where(end.terminated, (end.length - 1) * cfg.dt, duration)
        x = end.last_valid_state.x  # x_r = 0: upright at rest
        state_cost = p.angle_weight * (x[:n] ** 2).sum() + p.velocity_weight * (x[n:] ** 2).sum()
        return -(p.fall_weight * (last_valid_time - duration) ** 2 + state_cost)  # eq. 8.6

    def validate_params(self):
        p = self.params
        if np.any(np.asarray(p.push_low) > np.asarray(p.push_high)):
            raise ValueError(
                f"push_low={np.asarray(p.push_low).tolist()} must be <= push_high={np.asarray(p.push_high).tolist()}"
            )
        if float(p.control_noise_std) < 0:
            raise ValueError(f"control_noise_std={float(p.control_noise_std)} must be >= 0")


ENTRY_2LINK = TaskEntry(
    name="balance-2link",
    task_cls=Balance,
    config_cls=BalanceConfig,
    default_params=default_params,
    description="2-link humanoid push recovery, thesis Ch. 7/10 (35 kg, 1 m per link; F ~ U[0, 25] N·s)",
    config_defaults={"n_links": 2, "push_links": (1,), "reward": "ch10"},
)
ENTRY_4LINK = TaskEntry(
    name="balance-4link",
    task_cls=Balance,
    config_cls=BalanceConfig,
    default_params=default_params,
    description="4-link humanoid push recovery, thesis Ch. 8 (70 kg, 2 m; 25 N·s at the shoulder, σ = 10 N·m)",
    config_defaults={"n_links": 4, "push_links": (2,), "reward": "ch8", "substeps": 2},
)
