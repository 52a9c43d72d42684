"""The thesis Ch. 10 balancing problems (Figs. 10.4, 10.5a): velocity templates on ``balance-2link``.

Thesis §10.5.1 and appendix (spec part 4 §3.3, §4): the robot is pushed at t = 0 with an impulse
F (N·s); the policy is the sequence m1 (drive each joint to a set-point p1 in d1 + d2 s) then m2
(return to upright and stay) of :func:`mpjax.primitives.motion_templates.velocity_templates`,
PD-tracked, run open-loop by the SMDP executor (:func:`mpjax.primitives.smdp.fixed_schedule`).
Its parameters are the 12 of m1 and the 9 of m2, w (21,) — the thesis' appendix count (its text
says 19; spec §6 (2)) — each scaled to [0, 1] over the box :func:`template_box`.

Reward (Ch. 10): R(τ) = −2000 (T − 5)² − 0.01 Σ_t a_tᵀ a_t, T the fall time (5 s if balanced).

**Chosen** where the texts are silent:

* the model is :mod:`tasks.balance` (Ch. 7's masses, lengths and torque limits, Ch. 10's fall
  ranges, the push at the upper link's centre of mass, dt = 0.01 s, RK4);
* **the torque sum is read as an integral**, 0.01 Σ_t a_tᵀ a_t dt, i.e. ``torque_weight`` =
  0.01 · dt = 10⁻⁴ per step: as printed (no dt), 500 terms of a balancing torque of ~10² N·m
  cost ~10⁴, two orders above the thesis' final −51.2 (spec §6 (7)); read as an integral the
  same torques cost ~10², the thesis' order. Reports give the rewards in this reading and the
  relative I-vs-M gap, which does not depend on it;
* the parameter box (:func:`template_box`): durations d ∈ [0.02, 0.5] s (m2's d1 ∈ [0.02, 1] s),
  slopes c ∈ [0.05, 3] (m2's decay c2 ∈ [0.05, 10] 1/s), set-points p1 within the valid joint
  ranges, K_P ∈ [0, 3000] N·m/rad and K_D ∈ [0, 600] N·m·s/rad for every joint. The gains must
  reach past gravity's stiffness m g h ≈ 70 · 9.81 · 0.75 ≈ 500 N·m/rad about the ankle (PD
  saturated at the torque limits): with the first box we tried, K_P ≤ 2 τ_max (140 N·m/rad at
  the ankle), not one of 2000 uniform samples kept the *unpushed* robot upright; 3000 / 600 is
  the ankle-PD grid of ``scripts/balance_feasibility.py``;
* no control noise (the 2-link of Ch. 10 names none).
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from mpjax import sim
from mpjax.host import runloop
from mpjax.primitives import motion_templates as mt
from mpjax.primitives import smdp
from mpjax.rollout import rollout_batch
from mpjax.search import base, cmaes, vip
from tasks import registry
from tasks.experiments import twin_name
from tasks.experiments._contextual import ContextualProblem, box_map

DT = 0.01
TORQUE_WEIGHT = 0.01 * DT  # Ch. 10's 0.01 Σ aᵀa read as an integral (module docstring)
HORIZON = 500  # 5 s
GAIN_MAX = (3000.0, 600.0)  # K_P (N·m/rad), K_D (N·m·s/rad) box tops, every joint (module docstring)


def template_box(n_links: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) of the 2 + 5n + 1 + 4n template parameters in the library's layout (m1 then m2)."""
    task = registry.make(f"balance-{n_links}link")
    chain = task.params.chain
    q_low, q_high = np.asarray(chain.joint_low, np.float64), np.asarray(chain.joint_high, np.float64)
    n = n_links
    zeros = np.zeros(n)
    # m1: [d1, d2, c1 (n), c2 (n), p1 (n), kp (n), kd (n)]
    m1_low = np.concatenate([[0.02, 0.02], np.full(n, 0.05), np.full(n, 0.05), q_low, zeros, zeros])
    kp, kd = np.full(n, GAIN_MAX[0]), np.full(n, GAIN_MAX[1])
    m1_high = np.concatenate([[0.5, 0.5], np.full(n, 3.0), np.full(n, 3.0), q_high, kp, kd])
    # m2: [d1, c1 (n), c2 (n), kp (n), kd (n)]
    m2_low = np.concatenate([[0.02], np.full(n, 0.05), np.full(n, 0.05), zeros, zeros])
    m2_high = np.concatenate([[1.0], np.full(n, 3.0), np.full(n, 10.0), kp, kd])
    return np.concatenate([m1_low, m2_low]), np.concatenate([m1_high, m2_high])


def template_policy(task, n_links: int):
    """(the SMDP executor running m1 then m2 on ``task``, w (d_w,) ∈ [0, 1] ↦ its params over
    :func:`template_box`, d_w)."""
    library = mt.velocity_templates(mt.VelocityTemplateConfig(n_joints=n_links))
    policy = smdp.executor(task, library, smdp.fixed_schedule, smdp.ExecutorConfig(max_segments=2))
    low, high = template_box(n_links)
    to_box = box_map(low.astype(np.float32), high.astype(np.float32))
    n_m1 = library.templates[0].n_params
    templates = jnp.asarray([0, 1], jnp.int32)

    def to_policy_params(w):
        theta = to_box(w)
        rows = jnp.stack([library.pad(0, theta[:n_m1]), library.pad(1, theta[n_m1:])])
        return smdp.SMDPParams(choose=smdp.Schedule(templates=templates, params=rows), beta=jnp.zeros((), theta.dtype))

    return policy, to_policy_params, int(low.size)


def balance_task_name(n_links: int, backend: str = "analytic") -> str:
    """The registry name of the ``n_links`` balancer on ``backend`` (``"mjx"``: its MJX twin).

    Raises:
      ValueError: an unknown backend.
    """
    return twin_name(f"balance-{n_links}link", backend)


def balance_problem(
    push_low: float, push_high: float, horizon: int = HORIZON, backend: str = "analytic"
) -> ContextualProblem:
    """The 2-link problem with pushes F ~ U[push_low, push_high] N·s as the situation, on
    ``backend`` (``"mjx"``: ``balance-2link-mjx``, the push applied by MJX).

    Raises:
      ValueError: push_low > push_high, a negative push or an unknown backend.
    """
    if not 0 <= push_low <= push_high:
        raise ValueError(f"push_low={push_low}, push_high={push_high}: need 0 <= push_low <= push_high")
    task = registry.make(balance_task_name(2, backend), horizon=horizon)
    params = sim.analytic_task(task).params
    dtype = params.push_low.dtype
    task = sim.with_task_params(
        task,
        params.replace(
            push_low=jnp.full((1,), push_low, dtype),
            push_high=jnp.full((1,), push_high, dtype),
            torque_weight=jnp.asarray(TORQUE_WEIGHT, dtype),
        ),
    )
    policy, to_policy_params, param_dim = template_policy(task, 2)
    return ContextualProblem(
        task=task,
        policy=policy,
        to_policy_params=to_policy_params,
        param_dim=param_dim,
        situation_low=np.asarray([push_low]),
        situation_high=np.asarray([push_high]),
    )


def fall_time(cost: np.ndarray | float, torque_cost: np.ndarray | float = 0.0) -> np.ndarray:
    """The fall time T (s) implied by a cost −R = 2000 (T − 5)² + torque cost (5 if balanced)."""
    fall = np.maximum(np.asarray(cost) - np.asarray(torque_cost), 0.0)
    return 5.0 - np.sqrt(fall / 2000.0)


# ---------------------------------------------------------------------------------------------
# learners: every trial of a setting is one program per chunk of estimates (jit ∘ vmap over the
# trials), checkpointed per chunk. The push range of a trial is an argument, so trials with
# different forces (VIP-single) share the program.

SAMPLES = 30  # per policy estimate (thesis §10.5.1)
CMA_SIGMA0 = 0.25  # in the [0, 1] box (chosen; the thesis gives none, spec §6 (17))


def with_push(problem: ContextualProblem, low: jax.Array, high: jax.Array) -> ContextualProblem:
    """``problem`` with pushes F ~ U[low, high] (traced scalars allowed: the program is shared)."""
    params = sim.analytic_task(problem.task).params
    dtype = params.push_low.dtype
    low, high = jnp.atleast_1d(jnp.asarray(low, dtype)), jnp.atleast_1d(jnp.asarray(high, dtype))
    task = sim.with_task_params(problem.task, params.replace(push_low=low, push_high=high))
    return dataclasses.replace(problem, task=task, situation_low=low, situation_high=high)


def episode_at(problem: ContextualProblem, force: jax.Array, w: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(cost (), balanced () bool) of parameters w (d_w,) for the push ``force`` (no noise:
    deterministic). Balanced is read from the episode's fall flag: the cost cannot tell a
    late fall (≥ 0.2 for a fall in the last step) from a torque cost."""
    one = with_push(problem, force, force)
    params = jax.tree.map(lambda x: x[None], one.to_policy_params(jnp.clip(w, 0.0, 1.0)))
    keys = jax.random.PRNGKey(0)[None]
    traj = rollout_batch(keys, one.task, one.policy, params, params_batched=True, record="summary", mesh=None)
    return -traj.episode_return[0], ~traj.terminated[0] & ~traj.nonfinite[0]


def cost_at(problem: ContextualProblem, force: jax.Array, w: jax.Array) -> jax.Array:
    """() the cost of :func:`episode_at`."""
    return episode_at(problem, force, w)[0]


def vip_chunk_fn(problem: ContextualProblem, config: vip.Config, params: vip.Params, estimates: int):
    """``chunk(histories, keys, low (T,), high (T,), eval_forces (T, S)) -> (histories, eval (T, 2),
    samples (T,))``: ``estimates`` estimate-and-execute steps of every trial (30 samples each),
    then at the trial's evaluation forces the policy mean's reward and balanced fraction (means
    over the forces), and the mean reward of the chunk's samples."""

    def one(history, key, low, high, forces):
        mine = with_push(problem, low, high)

        def body(h, k):
            return vip.step(k, h, mine.situation, mine.costs, config, params, SAMPLES)

        history, metrics = jax.lax.scan(body, history, jax.random.split(key, estimates))
        scaled = jax.vmap(mine.scale_situation)(forces[:, None].astype(history.situations.dtype))
        means = jax.vmap(lambda s: vip.update(history, s, config, params)[0].mean)(scaled)
        costs, balanced = jax.vmap(lambda f, w: episode_at(problem, f, w))(forces, means)
        evaluation = jnp.stack([-jnp.mean(costs), jnp.mean(balanced.astype(costs.dtype))])
        return history, evaluation, -jnp.nanmean(metrics["cost_mean"])

    return jax.jit(jax.vmap(one))


def cma_chunk_fn(problem: ContextualProblem, generations: int):
    """As :func:`vip_chunk_fn` for CMA-ES (unaware of the situation): ``generations`` generations of
    the default population; eval (T, 3) is the best-so-far reward (single force), and the search
    mean's reward and balanced fraction at the evaluation forces (means over them)."""
    config = cmaes.Config(n=problem.param_dim)
    params = cmaes.default_params(config, sigma0=CMA_SIGMA0)
    method = base.METHODS.get("cmaes")
    box = base.make_bounds(0.0, 1.0, n=problem.param_dim)

    def one(carry, key, low, high, forces):
        mine = with_push(problem, low, high)

        def body(c, k):
            return base.generation(k, method, mine.costs, config, params, c, bounds=box)

        carry, metrics = jax.lax.scan(body, carry, jax.random.split(key, generations))
        center = cmaes.center(carry.state)
        costs, balanced = jax.vmap(lambda f: episode_at(problem, f, center))(forces)
        evaluation = jnp.stack([-carry.best_f, -jnp.mean(costs), jnp.mean(balanced.astype(costs.dtype))])
        return carry, evaluation, -jnp.nanmean(metrics["mean_f"])

    def start(key):
        return base.start(key, method, jnp.full((problem.param_dim,), 0.5, jnp.float32), config, params)

    return jax.jit(jax.vmap(one)), jax.vmap(start)


def run_trials(
    chunk,
    carry0,
    n_chunks: int,
    pushes: tuple[np.ndarray, np.ndarray],
    eval_forces: np.ndarray,
    seed: int,
    run_dir: Path,
    run_config: dict,
    eval_shape: tuple[int, ...] = (2,),
) -> dict:
    """Iterate ``chunk`` ``n_chunks`` times over the trials (checkpointed per chunk, resumable).

    Returns ``{"eval": (T, n_chunks, *eval_shape), "samples": (T, n_chunks), "carry", "wall_s"}``."""
    trials = int(np.shape(pushes[0])[0])
    shape = (trials, n_chunks, *eval_shape)
    state0 = {
        "carry": jax.tree.map(np.asarray, carry0),
        "eval": np.zeros(shape, np.float32),
        "samples": np.zeros((trials, n_chunks), np.float32),
        "done": np.zeros((), np.int32),
    }
    trial_keys = jax.random.split(jax.random.PRNGKey(seed), trials)
    low, high, forces = (jnp.asarray(a, jnp.float32) for a in (*pushes, eval_forces))

    def step(state, _key):
        i = int(state["done"])
        keys = jax.vmap(lambda k: jax.random.fold_in(k, i))(trial_keys)
        carry, ev, samples = chunk(state["carry"], keys, low, high, forces)
        new = {k: np.array(state[k]) for k in ("eval", "samples")}
        new["eval"][:, i], new["samples"][:, i] = np.asarray(ev), np.asarray(samples)
        new |= {"carry": jax.tree.map(np.asarray, carry), "done": np.asarray(i + 1, np.int32)}
        return new, {"chunk": i}

    options = runloop.RunOptions(
        run_dir=run_dir,
        iterations=n_chunks,
        checkpoint_every=1,
        resume=True,
        progress=False,
        cost_key=None,
        steps_key=None,
    )
    t0 = time.perf_counter()
    result = runloop.run(jax.random.PRNGKey(seed), step, state0, options, config=run_config)
    state = result.state
    return {
        "eval": state["eval"],
        "samples": state["samples"],
        "carry": state["carry"],
        "wall_s": time.perf_counter() - t0,
    }


# ---------------------------------------------------------------------------------------------
# the experiments (Figs. 10.4, 10.5a)

THESIS_FORCE = 25.0  # N·s (Figs. 10.4, 10.5a)
FORCE_SCALE = 1.0  # ours = thesis × FORCE_SCALE (a knob; at 0.8 every learner balances within 600 episodes)
PAPER_MULTI = {"I": -51.2, "M": -62.1}  # Fig. 10.5a finals, thesis units


@dataclasses.dataclass(frozen=True)
class BalanceMode:
    """Budget of a balancing run: ``chunks`` × ``estimates`` estimates of 30 samples per trial."""

    name: str
    trials: int
    chunks: int
    estimates: int
    capacity: int
    single_forces: int  # VIP-single: how many of the 10 forces 2.5 … 25 (scaled) are learned
    single_trials: int
    chunks4: int  # the 4-link's chunks (thesis: 60 000 episodes = 200 chunks)


BALANCE_MODES = {
    "quick": BalanceMode(
        "quick", trials=2, chunks=8, estimates=10, capacity=300, single_forces=5, single_trials=1, chunks4=8
    ),
    "full": BalanceMode(
        "full", trials=20, chunks=40, estimates=10, capacity=1000, single_forces=10, single_trials=20, chunks4=200
    ),
    "smoke": BalanceMode(
        "smoke", trials=2, chunks=2, estimates=2, capacity=64, single_forces=2, single_trials=1, chunks4=2
    ),
}


def _vip_setting(problem, mode: BalanceMode, projection: str, full: bool):
    config = vip.Config(
        situation_dim=1,
        param_dim=problem.param_dim,
        capacity=mode.capacity,
        projection=projection,
        learn_variances=full,
    )
    params = vip.default_params(config, n_act=5.0, zero_penalty=300.0)  # thesis §10.5.1
    histories = jax.tree.map(
        lambda a: np.broadcast_to(np.asarray(a), (mode.trials, *a.shape)), vip.empty_history(config)
    )
    return vip_chunk_fn(problem, config, params, mode.estimates), histories


def _learn_vip(problem, mode, pushes, forces, projection, full, seed, run_dir, trials=None):
    chunk, histories = _vip_setting(problem, mode, projection, full)
    trials = trials or mode.trials
    histories = jax.tree.map(lambda a: np.broadcast_to(a[:1], (trials, *a.shape[1:])).copy(), histories)
    run_config = {"mode": mode.name, "projection": projection, "full": full, "seed": seed, "trials": trials}
    return run_trials(chunk, histories, mode.chunks, pushes, forces, seed, run_dir, run_config)


def _learn_cma(problem, mode, pushes, forces, seed, run_dir):
    popsize = cmaes.default_popsize(problem.param_dim)
    generations = max(1, mode.estimates * SAMPLES // popsize)  # ≈ the episodes of a VIP chunk
    chunk, start = cma_chunk_fn(problem, generations)
    carry0 = start(jax.random.split(jax.random.PRNGKey(seed + 7), mode.trials))
    run_config = {"mode": mode.name, "method": "cmaes", "seed": seed, "generations": generations}
    out = run_trials(chunk, carry0, mode.chunks, pushes, forces, seed, run_dir, run_config, eval_shape=(3,))
    out["episodes_per_chunk"] = generations * popsize
    return out


def _const(mode, value, trials=None):
    return np.full(trials or mode.trials, value, np.float32)


def run_balance2(mode: BalanceMode, seed: int, run_root: Path, backend: str = "analytic") -> tuple[dict, dict, dict]:
    """Fig. 10.4: (a) one force, VIP-full vs VIP-diag vs CMA-ES (best so far); (b) a noisy force
    known to VIP, VIP-diag vs CMA-ES (its mean)."""
    problem = balance_problem(0.0, THESIS_FORCE, backend=backend)
    force = FORCE_SCALE * THESIS_FORCE
    noisy = (FORCE_SCALE * (THESIS_FORCE - 2.5), force)
    one = (_const(mode, force), _const(mode, force))
    at = np.full((mode.trials, 1), force, np.float32)
    curves, balanced, wall = {}, {}, {}

    def keep(name, out, reward_column, balanced_column):
        curves[name], balanced[name] = out["eval"][..., reward_column], out["eval"][..., balanced_column]
        wall[name] = out["wall_s"]

    for name, full in (("VIP-full", True), ("VIP-diag", False)):
        keep(name, _learn_vip(problem, mode, one, at, "I", full, seed, run_root / "fig10.4a" / name), 0, 1)
    cma = _learn_cma(problem, mode, one, at, seed, run_root / "fig10.4a" / "CMA-ES")
    keep("CMA-ES", cma, 0, 2)  # best so far; balanced: its mean
    # (b) the noisy force: evaluated at 5 forces across its range
    noisy_pushes = (_const(mode, noisy[0]), _const(mode, noisy[1]))
    grid = np.broadcast_to(np.linspace(*noisy, 5, dtype=np.float32), (mode.trials, 5))
    out = _learn_vip(problem, mode, noisy_pushes, grid, "I", False, seed, run_root / "fig10.4b" / "VIP-diag")
    keep("VIP-diag, noisy F", out, 0, 1)
    cma_noisy = _learn_cma(problem, mode, noisy_pushes, grid, seed, run_root / "fig10.4b" / "CMA-ES")
    keep("CMA-ES, noisy F", cma_noisy, 1, 2)  # its mean (unaware of F)
    median = {k: np.median(v, axis=0) for k, v in curves.items()}
    final = {k: float(m[-1]) for k, m in median.items()}
    episodes = (np.arange(mode.chunks) + 1) * mode.estimates * SAMPLES
    results = {
        "fig10.4a_full_vs_diag": {k: final[k] for k in ("VIP-full", "VIP-diag")},
        "fig10.4a_diag_vs_cma": {k: final[k] for k in ("VIP-diag", "CMA-ES")},
        "fig10.4b_vip_vs_cma": {"VIP": final["VIP-diag, noisy F"], "CMA-ES": final["CMA-ES, noisy F"]},
        "fig10.4b_noisy_vs_noiseless": {"noisy": final["VIP-diag, noisy F"], "noiseless": final["VIP-diag"]},
        "fig10.4a_diag_over_cma": final["VIP-diag"] / final["CMA-ES"],  # cost ratio (≈ 1: alike)
        "fig10.4b_noisy_over_noiseless": final["VIP-diag, noisy F"] / final["VIP-diag"],
        "balanced_vip_min": min(float(np.mean(balanced[k][:, -1])) for k in ("VIP-full", "VIP-diag")),
        "balanced_fraction": {k: float(np.mean(v[:, -1])) for k, v in balanced.items()},
    }
    data = {
        "episodes": episodes.tolist(),
        "median_reward": {k: m.tolist() for k, m in median.items()},
        "trial_final_reward": {k: np.asarray(v)[:, -1].tolist() for k, v in curves.items()},
        "trial_final_balanced": {k: np.asarray(v)[:, -1].tolist() for k, v in balanced.items()},
        "forces": {"single": force, "noisy": list(noisy), "thesis": THESIS_FORCE, "scale": FORCE_SCALE},
        "cma_episodes_per_chunk": cma["episodes_per_chunk"],
        "wall_s": wall,
    }
    figure = reward_figure(episodes, median, "Fig. 10.4: 2-link, one push (median reward of the policy mean)")
    return results, {"vip_balance2": figure}, data


def run_balance2_multi(
    mode: BalanceMode, seed: int, run_root: Path, backend: str = "analytic"
) -> tuple[dict, dict, dict]:
    """Fig. 10.5a: F ~ U[0, 25 s] (s = FORCE_SCALE), I- vs M-projection (VIP-diag), and VIP-single
    (one trial per force of 2.5 s … 25 s, ±1.25 s noise), all evaluated at the 10 forces."""
    problem = balance_problem(0.0, THESIS_FORCE, backend=backend)
    top = FORCE_SCALE * THESIS_FORCE
    test = np.linspace(0.1 * top, top, 10, dtype=np.float32)
    grid = np.broadcast_to(test, (mode.trials, 10))
    pushes = (_const(mode, 0.0), _const(mode, top))
    curves, balanced, wall = {}, {}, {}
    for projection in ("I", "M"):
        out = _learn_vip(problem, mode, pushes, grid, projection, False, seed, run_root / "fig10.5a" / projection)
        curves[projection], balanced[projection] = out["eval"][..., 0], out["eval"][..., 1]
        wall[projection] = out["wall_s"]
    # VIP-single: trials over (force, repeat); each evaluated at its own force
    forces = test[np.linspace(0, 9, mode.single_forces).round().astype(int)]
    per = np.repeat(forces, mode.single_trials)
    half = 0.05 * top  # ±1.25 N·s scaled
    out = _learn_vip(
        problem,
        mode,
        (per - half, per + half),
        per[:, None],
        "I",
        False,
        seed,
        run_root / "fig10.5a" / "single",
        trials=per.size,
    )
    wall["single"] = out["wall_s"]
    single = np.asarray(out["eval"]).reshape(mode.single_forces, mode.single_trials, mode.chunks, 2)
    curves["VIP-single"] = single[..., 0].mean(axis=0)  # the mean over the forces, per repeat
    balanced["VIP-single"] = single[..., 1].mean(axis=0)
    median = {k: np.median(v, axis=0) for k, v in curves.items()}
    final = {k: float(m[-1]) for k, m in median.items()}
    half_way = max(1, mode.chunks // 2)
    results = {
        "fig10.5a_i_vs_m": {"I": final["I"], "M": final["M"]},
        "fig10.5a_i_thesis_units": final["I"],
        "fig10.5a_gap": (final["I"] - final["M"]) / abs(final["M"]) if final["M"] else float("nan"),
        "balanced_fraction": {k: float(np.median(v[:, -1])) for k, v in balanced.items()},
        "fig10.5a_joint_vs_single": {
            "joint": float(np.mean(median["I"][:half_way])),
            "single": float(np.mean(median["VIP-single"][:half_way])),
        },
    }
    episodes = (np.arange(mode.chunks) + 1) * mode.estimates * SAMPLES
    data = {
        "episodes": episodes.tolist(),
        "test_forces": test.tolist(),
        "single_forces": forces.tolist(),
        "median_reward": {k: m.tolist() for k, m in median.items()},
        "trial_final_reward": {k: np.asarray(v)[:, -1].tolist() for k, v in curves.items()},
        "wall_s": wall,
    }
    figure = reward_figure(episodes, median, f"Fig. 10.5a: 2-link, F ~ U[0, {top:g}] N·s (median reward at 10 forces)")
    return results, {"vip_balance2_multi": figure}, data


def reward_figure(episodes, median, title):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for name, curve in median.items():
        ax.plot(episodes, -np.asarray(curve), label=name)
    ax.set_yscale("log")
    ax.set_xlabel("episodes per trial")
    ax.set_ylabel("−reward (cost; log)")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


# ---------------------------------------------------------------------------------------------
# the 4-link (Figs. 10.5b, 10.6): a 4-D push, one component per body part

N_DIRECTIONS = 16
DIRECTION_NOISE = 2.5  # N·s, per component (chosen: the thesis does not say where the ±2.5 enters)
DIRECTION_SEED = 2010
SNAPSHOT_TIMES = (0.1, 0.6, 1.1, 1.6, 2.1)  # s, Fig. 10.6


def push_directions(seed: int = DIRECTION_SEED) -> np.ndarray:
    """(16, 4) unit push directions, one component per link (ankle … arm), all ≥ 0 (chosen: pushes
    from behind, the direction of every push of Ch. 8; the thesis says only "random")."""
    d = np.abs(np.random.default_rng(seed).standard_normal((N_DIRECTIONS, 4)))
    return (d / np.linalg.norm(d, axis=1, keepdims=True)).astype(np.float32)


@dataclasses.dataclass(frozen=True)
class DirectionalPushProblem(ContextualProblem):
    """The 4-link problem: an episode's push is F = |F| d_k + ε, k ~ U{1 … 16}, ε ~ U[−2.5, 2.5]⁴
    (the key decides; the situation is F scaled by [−2.5, |F| + 2.5] per component)."""

    directions: np.ndarray | None = None
    magnitude: float = THESIS_FORCE

    def push(self, key) -> jax.Array:
        k_dir, k_noise = jax.random.split(jax.random.fold_in(key, 4))
        d = jnp.asarray(self.directions)[jax.random.randint(k_dir, (), 0, self.directions.shape[0])]
        noise = jax.random.uniform(k_noise, d.shape, d.dtype, -DIRECTION_NOISE, DIRECTION_NOISE)
        return self.magnitude * d + noise

    def pushed(self, force: jax.Array) -> ContextualProblem:
        params = sim.analytic_task(self.task).params
        force = force.astype(params.push_low.dtype)
        task = sim.with_task_params(self.task, params.replace(push_low=force, push_high=force))
        return dataclasses.replace(self, task=task)

    def situation(self, key) -> jax.Array:
        return self.scale_situation(self.push(key))

    def costs(self, key, w) -> jax.Array:
        return ContextualProblem.costs(self.pushed(self.push(key)), key, w)


def balance4_problem(horizon: int = HORIZON, backend: str = "analytic") -> DirectionalPushProblem:
    """``balance-4link`` (on ``backend``: ``"mjx"`` its MJX twin) with Ch. 10's reward (torque
    term as for the 2-link), no control noise, a push at every link's centre of mass along +x
    (chosen, as the 2-link's), and the 39 velocity-template parameters."""
    task = registry.make(balance_task_name(4, backend), horizon=horizon, reward="ch10", push_links=(0, 1, 2, 3))
    p = sim.analytic_task(task).params
    dtype = p.push_low.dtype
    task = sim.with_task_params(
        task,
        p.replace(
            push_distance=jnp.asarray(p.chain.com, dtype),
            push_direction=jnp.tile(jnp.asarray([[1.0, 0.0]], dtype), (4, 1)),
            control_noise_std=jnp.zeros((), dtype),
            torque_weight=jnp.asarray(TORQUE_WEIGHT, dtype),
            fall_weight=jnp.asarray(2000.0, dtype),
        ),
    )
    policy, to_policy_params, param_dim = template_policy(task, 4)
    return DirectionalPushProblem(
        task=task,
        policy=policy,
        to_policy_params=to_policy_params,
        param_dim=param_dim,
        situation_low=np.full(4, -DIRECTION_NOISE),
        situation_high=np.full(4, THESIS_FORCE + DIRECTION_NOISE),
        directions=push_directions(),
    )


def _trajectory_at(problem: DirectionalPushProblem, force: jax.Array, w: jax.Array):
    """(cost (), joint angles (T, 4)) of one noise-free episode of w at push ``force`` (4,)."""
    one = problem.pushed(force)
    params = jax.tree.map(lambda x: x[None], one.to_policy_params(jnp.clip(w, 0.0, 1.0)))
    traj = rollout_batch(
        jax.random.PRNGKey(0)[None], one.task, one.policy, params, params_batched=True, record="full", mesh=None
    )
    return -traj.episode_return[0], traj.observations[0, :, :4]


def vip4_chunk_fn(problem: DirectionalPushProblem, config: vip.Config, params: vip.Params, estimates: int):
    """``chunk(histories, keys) -> (histories, eval (T, 2, 16): the policy mean's rewards and
    balanced flags at the 16 noise-free pushes, samples (T,))``."""
    forces = jnp.asarray(problem.magnitude * problem.directions)

    def one(history, key):
        def body(h, k):
            return vip.step(k, h, problem.situation, problem.costs, config, params, SAMPLES)

        history, metrics = jax.lax.scan(body, history, jax.random.split(key, estimates))
        scaled = jax.vmap(problem.scale_situation)(forces)
        means = jax.vmap(lambda s: vip.update(history, s, config, params)[0].mean)(scaled)
        costs, ok = jax.vmap(lambda f, w: episode_at(problem, f, w))(forces, means)
        return history, jnp.stack([-costs, ok.astype(costs.dtype)]), -jnp.nanmean(metrics["cost_mean"])

    return jax.jit(jax.vmap(one))


def run_balance4(mode: BalanceMode, seed: int, run_root: Path, backend: str = "analytic") -> tuple[dict, dict, dict]:
    """Figs. 10.5b/10.6: VIP-diag (n_act = 10, P_z = 10⁵) on the 16 push directions; the final
    policy mean's balanced fraction, rewards and joint postures at the snapshot times."""
    problem = balance4_problem(backend=backend)
    config = vip.Config(situation_dim=4, param_dim=problem.param_dim, capacity=mode.capacity, projection="I")
    params = vip.default_params(config, n_act=10.0, zero_penalty=1e5)  # thesis §10.5.2
    chunk4 = vip4_chunk_fn(problem, config, params, mode.estimates)
    histories = jax.tree.map(
        lambda a: np.broadcast_to(np.asarray(a), (mode.trials, *a.shape)).copy(), vip.empty_history(config)
    )

    def chunk(h, keys, _low, _high, _forces):
        return chunk4(h, keys)

    dummy = np.zeros(mode.trials, np.float32)
    run_config = {"mode": mode.name, "seed": seed, "trials": mode.trials, "part": "balance4"}
    out = run_trials(
        chunk,
        histories,
        mode.chunks4,
        (dummy, dummy),
        dummy[:, None],
        seed,
        run_root / "fig10.5b",
        run_config,
        eval_shape=(2, N_DIRECTIONS),
    )
    rewards = np.asarray(out["eval"])[:, :, 0]  # (T, chunks, 16)
    balanced = np.asarray(out["eval"])[:, :, 1] > 0.5
    # the snapshot postures of the final policy means of trial 0 (Fig. 10.6)
    final_h = jax.tree.map(lambda a: jnp.asarray(a[0]), out["carry"])
    forces = jnp.asarray(problem.magnitude * problem.directions)
    means = jax.vmap(lambda s: vip.update(final_h, s, config, params)[0].mean)(
        jax.vmap(problem.scale_situation)(forces)
    )
    _, angles = jax.jit(jax.vmap(lambda f, w: _trajectory_at(problem, f, w)))(forces, means)
    steps = (np.asarray(SNAPSHOT_TIMES) / DT).round().astype(int)
    postures = np.asarray(angles)[:, steps]  # (16, 5, 4)
    dominant = np.argmax(np.abs(postures[:, 1]), axis=1)  # the most deflected joint at t = 0.6 s
    ok = np.asarray(balanced[0, -1])
    results = {
        "fig10.5b_balanced_fraction": float(np.median(balanced[:, -1].mean(axis=1))),
        "fig10.5b_final_reward": float(np.median(rewards[:, -1].mean(axis=1))),
        "fig10.6_strategies": int(np.unique(dominant[ok]).size) if ok.any() else 0,
    }
    episodes = (np.arange(mode.chunks4) + 1) * mode.estimates * SAMPLES
    median = {"VIP-diag (mean reward at 16 pushes)": np.median(rewards.mean(axis=2), axis=0)}
    data = {
        "episodes": episodes.tolist(),
        "median_reward": {k: v.tolist() for k, v in median.items()},
        "balanced_fraction": np.median(balanced.mean(axis=2), axis=0).tolist(),
        "directions": problem.directions.tolist(),
        "snapshot_postures_trial0": postures.tolist(),
        "dominant_joint_t0.6": dominant.tolist(),
        "wall_s": out["wall_s"],
    }
    figures = {
        "vip_balance4": reward_figure(episodes, median, "Fig. 10.5b: 4-link, |F| = 25 N·s in 16 directions"),
        "vip_balance4_snapshots": snapshot_figure(problem, postures, ok),
    }
    return results, figures, data


def snapshot_figure(problem: DirectionalPushProblem, postures: np.ndarray, balanced: np.ndarray):
    """Fig. 10.6: stick figures of four pushes at the snapshot times."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from mpjax.dynamics import nlink

    chain = sim.analytic_task(problem.task).params.chain
    shown = list(range(4))
    fig, axes = plt.subplots(len(shown), len(SNAPSHOT_TIMES), figsize=(2 * len(SNAPSHOT_TIMES), 2.2 * len(shown)))
    for r, k in enumerate(shown):
        for c, t in enumerate(SNAPSHOT_TIMES):
            ax = axes[r, c]
            xy = np.asarray(nlink.joint_positions(chain, jnp.asarray(postures[k, c], chain.length.dtype)))
            ax.plot(xy[:, 0], xy[:, 1], "o-", color="C0" if balanced[k] else "C3", lw=2, ms=3)
            ax.set_xlim(-1.2, 1.2)
            ax.set_ylim(-0.1, 2.2)
            ax.set_aspect("equal")
            ax.set_xticks([])
            ax.set_yticks([])
            if r == 0:
                ax.set_title(f"t = {t:.1f} s", fontsize=8)
            if c == 0:
                d = problem.directions[k]
                ax.set_ylabel("F ∝ (" + ", ".join(f"{v:.2f}" for v in d) + ")", fontsize=6)
    fig.suptitle("Fig. 10.6: learned strategies for four push directions (blue: balanced)", fontsize=9)
    fig.tight_layout()
    return fig
