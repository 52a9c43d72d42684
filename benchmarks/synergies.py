"""Benchmark ``synergies``: the kinematic-synergy look-up tables, closed-loop balance episodes in
MJX against MuJoCo C, and one control step of synergy control against the online pseudo-inverse
(thesis Ch. 6; issue 20).

* **LUT build** — both synergies of double support (Φ_x, Φ_z, 40 entries per direction, 160
  entries of steps 1 + 2) from q_init: ``ks.build`` jitted (one program; compile apart, one
  warm-up, the median of 5 runs, ``block_until_ready``) against the same algorithm in NumPy on
  MuJoCo C's kinematics and Jacobians (``mj_kinematics``, ``mj_comPos``, ``mj_jacSubtreeCom``,
  ``mj_jacSite``, ``mj_jacBody``; :func:`numpy_build`, the way one would write it without JAX),
  timed in the same process. The row says how far the two tables differ (rad).
* **Balance episodes** — B closed-loop episodes of 2 s (250 control steps of 8 ms, 1000 physics
  steps of 2 ms; the synergy PD loop at (20, 0), the E1 winds shifted to 0.5–1.5 s, a level
  platform): ``rollout_batch`` on the MJX task jitted (float32) against
  :class:`tasks.hoap2_task.MujocoBalance` (``mujoco.rollout`` over all host threads, float64, the
  same JAX controller jitted and vmapped on the host); ``episodes_per_s`` is ours, ``ratio`` =
  peer_s / ours_s (> 1: MJX faster).
* **Control step** — one ``act`` of :class:`~mpjax.primitives.synergy_control.SynergyBalance`
  (two table interpolations) against one of :class:`~mpjax.primitives.synergy_control.OnlineJPI`
  (the Jacobian of 11 output rows by forward-mode differentiation of the kinematics and an
  11 × 11 solve), both jitted, one episode, the median of 300 calls each (host dispatch
  included: the cost a control loop pays); the thesis reports 80×.

Sizes: ``--quick`` B ∈ {2, 8}; full on a CPU {1, 8, 32, 128}, on a GPU {64, 1024, 4096};
``--sizes`` replaces them. Measured (2026-12-24): the 2-core CPU at B ∈ {1, 8, 32} (B = 128 is
13 min of MJX on it) and an H200 at B ∈ {64, 4096} (``MPJAX_COMMIT=51f4a05 bash
scripts/gpu_bench.sh synergies@64,4096:540``, 252 s); the GPU's B = 1024 row is not measured
(``synergies@1024:300`` fills it). On the CPU MuJoCo C is 1.4–3.6× faster than MJX and the NumPy
builder 1.7× faster than the jitted one (its 160 entries are sequential: a CPU runs each small
step faster without XLA's dispatch); on the H200 MJX runs 1060 two-second episodes/s at B = 4096,
4.3× mujoco.rollout on the host's 16 threads. The two builders' tables agree to 10⁻⁶ rad.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from mpjax.host.bench import Benchmark, Timing, register, row, time_jax, time_python

QUICK_BATCHES = (2, 8)
CPU_BATCHES = (1, 8, 32, 128)
GPU_BATCHES = (64, 1024, 4096)
EPISODE_S = 2.0


def _vee(r: np.ndarray) -> np.ndarray:
    return 0.5 * np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])


def _cross(v: np.ndarray) -> np.ndarray:
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


def numpy_build(mj_model: Any, config: Any, support: Any, q_init: np.ndarray) -> np.ndarray:
    """The LUT builder of :func:`mpjax.primitives.synergies.build` in NumPy on MuJoCo C: the same
    rows, steps, damping, step limit and tolerance, Jacobians from MuJoCo's. Returns the table
    (2, 2J + 1, n)."""
    import mujoco

    from tasks import hoap2

    lay = hoap2.layout(mj_model)
    data = mujoco.MjData(mj_model)
    dofs = np.asarray(lay.dof)
    joints, closure = np.asarray(config.joints), np.asarray(config.closure)
    active = np.asarray(support.active, np.float64)
    closing = float(support.closing)
    single = float(support.single)
    k = np.asarray(support.half_extent, np.float64)
    jp, jr = np.zeros((3, mj_model.nv)), np.zeros((3, mj_model.nv))

    def evaluate(q):
        data.qpos[:] = 0
        data.qpos[lay.root_qpos + 3] = 1.0
        data.qpos[list(lay.qpos)] = q
        mujoco.mj_kinematics(mj_model, data)
        mujoco.mj_comPos(mj_model, data)
        r_l, p_l = data.site_xmat[lay.left_sole].reshape(3, 3), data.site_xpos[lay.left_sole].copy()
        com = data.subtree_com[lay.torso].copy()
        r_t = data.xmat[lay.torso].reshape(3, 3)
        p_r, r_r = data.site_xpos[lay.right_sole].copy(), data.site_xmat[lay.right_sole].reshape(3, 3)
        mujoco.mj_jacSite(mj_model, data, jp, jr, lay.left_sole)
        jpl, jwl = jp[:, dofs].copy(), jr[:, dofs].copy()
        mujoco.mj_jacSubtreeCom(mj_model, data, jp, lay.torso)
        jc = jp[:, dofs].copy()
        mujoco.mj_jacBody(mj_model, data, jp, jr, lay.torso)
        jwt = jr[:, dofs].copy()
        mujoco.mj_jacSite(mj_model, data, jp, jr, lay.right_sole)
        jpr, jwr = jp[:, dofs].copy(), jr[:, dofs].copy()
        v_c, v_r = com - p_l, p_r - p_l
        return {
            "com": r_l.T @ v_c,
            "torso": r_l.T @ r_t,
            "right_pos": r_l.T @ v_r,
            "right_rot": r_l.T @ r_r,
            "j_com": r_l.T @ (jc - jpl + _cross(v_c) @ jwl),
            "j_torso": r_l.T @ (jwt - jwl),
            "j_rpos": r_l.T @ (jpr - jpl + _cross(v_r) @ jwl),
            "j_rrot": r_l.T @ (jwr - jwl),
        }

    def pinv_step(jac, err):
        gram = jac @ jac.T + config.damping**2 * np.eye(jac.shape[0])
        step = jac.T @ np.linalg.solve(gram, err)
        return step * min(1.0, config.max_step / max(np.abs(step).max(), 1e-12))

    f0 = evaluate(q_init)
    origin = (1 - single) * 0.5 * f0["right_pos"]
    pos_ref, rot_ref = f0["right_pos"], f0["right_rot"]
    height = (f0["com"] - origin)[2]
    rows = [0, 1, 3, 4, 5]

    def error(f, goal):
        upper = np.concatenate([f["com"] - origin, _vee(f["torso"])])[rows]
        close = np.concatenate([f["right_pos"] - pos_ref, _vee(f["right_rot"] @ rot_ref.T)])
        return max(np.abs(upper - goal).max(), closing * np.abs(close).max())

    table = np.zeros((2, 2 * config.entries + 1, len(q_init)))
    for axis in (0, 1):
        for direction in (1.0, -1.0):
            q = np.array(q_init, np.float64)
            for j in range(1, config.entries + 1):
                target = np.zeros(3)
                target[axis] = k[axis] * direction * j / config.entries
                target[2] = height
                goal = np.concatenate([target, np.zeros(3)])[rows]
                f = evaluate(q)
                it = 0
                while error(f, goal) > config.tol and it < config.max_iter:
                    value = np.concatenate([f["com"] - origin, _vee(f["torso"])])[rows]
                    jac = np.vstack([f["j_com"], f["j_torso"]])[rows][:, joints] * active[None, :]
                    q[joints] += active * pinv_step(jac, goal - value)
                    for _ in range(config.closure_steps if closing else 0):
                        f = evaluate(q)
                        err_c = np.concatenate([f["right_pos"] - pos_ref, _vee(f["right_rot"] @ rot_ref.T)])
                        jac_c = np.vstack([f["j_rpos"], f["j_rrot"]])[:, closure]
                        q[closure] += pinv_step(jac_c, -err_c)
                    f = evaluate(q)
                    it += 1
                table[axis, config.entries + int(direction) * j] = q - q_init
    return table


def _lut_row(robot: Any) -> dict:
    from mpjax.primitives import synergies as ks

    model, config, support, q_init = robot.model, robot.config, robot.support, robot.synergies.q_init
    ours = time_jax(lambda m, s, q: ks.build(m, config, s, q).table, model, support, q_init)
    out: dict = {}
    peer = time_python(
        lambda: out.update(table=numpy_build(robot.mj_model, config, support, np.asarray(q_init, np.float64)))
    )
    diff = float(np.abs(out["table"] - np.asarray(robot.synergies.table)).max())
    entries = 4 * config.entries
    return row(
        f"LUT build: Φ_x and Φ_z, {entries} entries",
        ours,
        "the same algorithm in NumPy on MuJoCo C's Jacobians",
        peer.median_s,
        peer_runs_s=list(peer.times_s),
        entries=entries,
        table_abs_diff_max_rad=diff,
        entries_per_s=entries / ours.median_s,
    )


def _episodes(robot: Any, b: int) -> dict:
    from mpjax import rollout
    from mpjax.primitives import synergy_control as sc
    from tasks import hoap2
    from tasks import hoap2_task as ht

    n = round(EPISODE_S / (hoap2.TIMESTEP * hoap2.CONTROL_SKIP))
    wind = np.zeros((b, n, 3))
    t = np.arange(n) * hoap2.TIMESTEP * hoap2.CONTROL_SKIP
    wind[:, (t >= 0.5) & (t < 1.5)] = ht.winds(int(20 / 0.008))[int(15 / 0.008)]  # W₂ for a second
    params = ht.batch_params(
        b,
        robot.synergies,
        gains=(20.0, 0.0),
        reference=np.zeros((n, 2)),
        program=np.broadcast_to(robot.q_init, (n, 25)),
        mask=robot.leg_mask,
        s0=np.zeros(2),
        enabled=1.0,
        half_extent=hoap2.SP_HALF,
    )
    q0, origin = np.broadcast_to(robot.q_init, (b, 25)), np.broadcast_to(robot.origin, (b, 3))
    platform = np.zeros((b, n, 2))
    task = ht.make_task(robot.mj_model, robot.q_init, robot.origin, platform[0], wind[0])
    fields = {"wind": jnp.asarray(wind, jnp.float32)}
    task_b = dataclasses.replace(task, **fields)
    axes = dataclasses.replace(jax.tree.map(lambda _: None, task_b), wind=0)
    keys = jax.random.split(jax.random.PRNGKey(0), b)
    policy = sc.SynergyBalance()

    def ours_fn(keys, params):
        traj = rollout.rollout_batch(
            keys, task_b, policy, params, params_batched=True, task_axes=axes, record="summary"
        )
        return traj.length, traj.terminated

    ours = time_jax(ours_fn, keys, params)
    lengths = np.asarray(jax.jit(ours_fn)(keys, params)[0])
    peer_sim = ht.MujocoBalance(robot.mj_model)
    last: dict = {}
    try:
        peer = time_python(
            lambda: last.update(peer_sim.run(keys, policy, params, q0, origin, platform, wind, params_batched=True))
        )
    finally:
        peer_sim.close()
    return row(
        f"balance episodes B={b}",
        ours,
        f"MujocoBalance (mujoco.rollout, {peer_sim.nthread} threads, the same controller)",
        peer.median_s,
        peer_runs_s=list(peer.times_s),
        episodes=b,
        control_steps=n,
        physics_steps=4 * n,
        simulated_s=EPISODE_S,
        episodes_per_s=b / ours.median_s,
        peer_episodes_per_s=b / peer.median_s,
        ours_fell=int((lengths < n).sum()),
        peer_fell=int(last["fell"].sum()),
    )


def _control_step_row(robot: Any) -> dict:
    from tasks.experiments.synergies import control_step_cost

    cost = control_step_cost(robot)
    return row(
        "control step: synergy lookup (ours) vs online JPI (peer), one episode",
        Timing(0.0, tuple(cost["times_s"]["synergies"])),
        "online JPI (mpjax.primitives.synergy_control.OnlineJPI)",
        cost["online JPI"] * 1e-6,
        synergy_us=cost["synergies"],
        jpi_us=cost["online JPI"],
        thesis_ratio=80.0,
    )


def run(quick: bool, sizes: tuple[int, ...] | None = None) -> list[dict]:
    from tasks import hoap2_task as ht

    platform = jax.devices()[0].platform
    batches = sizes or (QUICK_BATCHES if quick else (CPU_BATCHES if platform == "cpu" else GPU_BATCHES))
    if any(int(b) < 1 for b in batches):
        raise ValueError(f"sizes={batches!r}: allowed are batch sizes ≥ 1")
    start = time.perf_counter()
    robot = ht.setup()
    rows = [_lut_row(robot), _control_step_row(robot)]
    rows += [_episodes(robot, int(b)) for b in batches]
    rows[0]["setup_s"] = time.perf_counter() - start
    return rows


register(
    Benchmark(
        name="synergies",
        description="Kinematic synergies: LUT build (JAX vs NumPy on MuJoCo C), closed-loop balance episodes/s "
        "(MJX vs mujoco.rollout), control-step cost (synergy lookup vs online JPI).",
        run=run,
        notes=__doc__.split("\n\n", 1)[1].strip(),
    )
)
