"""Reproduction ``vip``: thesis Ch. 10 — variational inference for policy search (VIP).

Sub-experiments (each also registered on its own, ``mpjax reproduce vip-<part>``):

* ``toy`` — Figs. 10.1/10.2: one VIP estimate (:func:`mpjax.search.vip.update`) of fixed sample
  sets. Fig. 10.1, a bimodal target over one parameter: the M-projection (weighted ML) straddles
  both modes, the I-projection picks one. Fig. 10.2, a non-concave target over (s, w) whose
  positive region is a curved ridge w = r(s); the state mean clamped at six situations s₁ … s₆:
  the I-projection's conditional means stay on the ridge, the M-projection's leave it.
* ``cannon`` — Fig. 10.3: VIP (I-projection) vs VIP with the M-projection on the cannon task
  (2-D situation [d, f], 2-D parameters [α, v], C = 20 (x − d)²), evaluated every 50 episodes
  on the same 20 test situations by the miss distance |x − d| of the policy mean; the thesis'
  finals are I 0.08 m, M 0.26 m. Beside them the thesis' baselines of
  :mod:`tasks.experiments._vip_baselines` (their choices are documented there): CRKR ("as fast
  as M, but worse") and the finite-difference policy gradient over fixed state basis functions
  ("converged only after approximately 10⁵ episodes"), on the same test situations.

* ``balance2`` — Fig. 10.4 on ``balance-2link`` (:mod:`tasks.experiments._vip_balance`, which
  documents its choices): one push F = 25 N·s, VIP-full vs VIP-diag vs CMA-ES (best so far); a
  noisy push F ∈ [22.5, 25] N·s known to VIP, VIP-diag vs CMA-ES.
* ``balance2-multi`` — Fig. 10.5a: pushes F ~ U[0, 25] N·s, I- vs M-projection (VIP-diag) and
  VIP-single runs at single forces, evaluated at 10 forces.

The three balancing parts take ``--backend mjx`` (``mpjax reproduce vip-balance2 --backend mjx``):
the same problems on the MJX twins ``balance-2link-mjx`` / ``balance-4link-mjx`` (MJX integrates
the same equations and applies the push; rewards, templates and claims are the analytic run's),
their checkpoints under ``vip-mjx``.

* ``balance4`` — Figs. 10.5b/10.6: the 4-link with a 4-D push (one component per link, |F| = 25
  N·s in 16 directions ± 2.5 N·s), VIP-diag over 39 template parameters; the balanced fraction
  of the final policy mean and stick-figure snapshots at t = 0.1 … 2.1 s.

Settings (thesis §10.5; spec part 4 §3.5): n_act = 5, P_z = 10, L = 10 outer and 10 inner
iterations. **Chosen** (the texts are silent): one sample per policy estimate on the cannon
(the thesis gives 30 only for balancing); the history length N, the episodes per trial and the
trials per mode are in :data:`QUICK` and :data:`FULL`; the 20 test situations are the task's
reset contexts of ``jax.random.split(PRNGKey(2011), 20)`` (``_vip_baselines.test_keys``); the
toy targets (below) are ours, as
the thesis gives no formulas for them. Every trial of a mode runs as one program per 50-episode
chunk (``jit(vmap)`` over the trials), checkpointed per chunk by :mod:`mpjax.host.runloop`, so an
interrupted run resumes where it stopped.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Iterable

import jax
import jax.numpy as jnp
import numpy as np

from mpjax.host import runloop
from mpjax.host.bench import code_id
from mpjax.host.claims import AtLeast, AtMost, ClaimSpec, Holds, Ordering, Within, evaluate, table
from mpjax.host.report import Report
from mpjax.search import contextual, vip
from tasks.experiments import BACKENDS, Experiment, ExperimentArgs, check_parts, on_backend, register
from tasks.experiments import _vip_balance as balance
from tasks.experiments import _vip_baselines as baselines
from tasks.experiments._ch8 import RUNS
from tasks.experiments._contextual import ContextualProblem

NAME = "vip"
PARTS = ("toy", "cannon", "balance2", "balance2-multi", "balance4")
MJX_PARTS = ("balance2", "balance2-multi", "balance4")  # those with an MJX twin (``--backend mjx``)
EVAL_EVERY = baselines.EVAL_EVERY  # episodes between evaluations (thesis: every 50 episodes)
PAPER_MISS = {"I": 0.08, "M": 0.26}  # m, Fig. 10.3 finals


@dataclasses.dataclass(frozen=True)
class Mode:
    name: str
    quick: bool
    trials: int
    episodes: int
    capacity: int
    fd_episodes: int  # the finite-difference baseline's budget


QUICK = Mode("quick", True, trials=4, episodes=400, capacity=200, fd_episodes=20_200)
FULL = Mode("full", False, trials=20, episodes=2000, capacity=1000, fd_episodes=202_000)
SMOKE = Mode("smoke", True, trials=2, episodes=100, capacity=16, fd_episodes=2020)  # tests only


# ---------------------------------------------------------------------------------------------
# toy (Figs. 10.1, 10.2)

BIMODAL_MODES = (0.25, 0.7)
BIMODAL_WIDTH = 0.05
RIDGE_WIDTH = 0.06
CLAMPED_SITUATIONS = np.linspace(0.1, 0.9, 6)


def ridge(s):
    """The curved ridge r(s) of the non-concave target (our choice: 0.5 + 0.3 sin 2πs)."""
    return 0.5 + 0.3 * np.sin(2 * np.pi * s)


def _toy_config(situation_dim: int, capacity: int, projection: str) -> vip.Config:
    # the toys compare the projections themselves: no baseline, ρ = 1 (p_R ∝ the target density)
    return vip.Config(
        situation_dim=situation_dim,
        param_dim=1,
        capacity=capacity,
        projection=projection,
        outer_iterations=1,
        baseline=False,
        adaptive_temperature=False,
    )


def run_toy(mode: Mode, seed: int) -> tuple[dict, dict, dict]:
    rng = np.random.default_rng(seed)
    n = 400
    w = rng.uniform(0, 1, (n, 1))
    density = sum(np.exp(-0.5 * ((w[:, 0] - c) / BIMODAL_WIDTH) ** 2) for c in BIMODAL_MODES)
    bimodal = contextual.append(contextual.empty(n, 0, 1), np.zeros((0,)), w, -np.log(density + 1e-12))
    fig1 = {}
    for projection in ("I", "M"):
        config = _toy_config(0, n, projection)
        params = vip.default_params(config, n_act=1.0)
        estimate, _ = jax.jit(vip.update, static_argnums=2)(bimodal, jnp.zeros((0,)), config, params)
        fig1[projection] = (float(estimate.mean[0]), float(jnp.sqrt(estimate.cov[0, 0])))
    # Fig. 10.2: samples over (s, w) ∈ [0, 1]², log-target −½((w − r(s))/width)² (negative reward
    # off the ridge), the state mean clamped at six situations
    m = 2000
    x = rng.uniform(0, 1, (m, 2))
    cost = 0.5 * ((x[:, 1] - ridge(x[:, 0])) / RIDGE_WIDTH) ** 2
    history = contextual.append(contextual.empty(m, 1, 1), x[:, :1], x[:, 1:], cost)
    fig2 = {}
    for projection in ("I", "M"):
        config = _toy_config(1, m, projection)
        params = vip.default_params(config, n_act=1.0)
        one = jax.jit(lambda s, c=config, p=params: vip.update(history, s, c, p)[0])
        estimates = jax.vmap(one)(jnp.asarray(CLAMPED_SITUATIONS, jnp.float32)[:, None])
        fig2[projection] = np.asarray(estimates.mean[:, 0])
    off_ridge = {p: np.abs(fig2[p] - ridge(CLAMPED_SITUATIONS)) for p in fig2}
    results = {
        "bimodal_I_mode_distance": min(abs(fig1["I"][0] - c) for c in BIMODAL_MODES),
        "bimodal_M_mean": fig1["M"][0],
        "bimodal_std": {"I": fig1["I"][1], "M": fig1["M"][1]},
        "ridge_on": {p: int(np.sum(off_ridge[p] < 2 * RIDGE_WIDTH)) for p in off_ridge},
        "ridge_distance": {p: float(np.mean(off_ridge[p])) for p in off_ridge},
    }
    figures = {"vip_toy": _toy_figure(w, density, fig1, x, fig2)}
    data = {
        "bimodal": {p: list(v) for p, v in fig1.items()},
        "ridge_means": {p: v.tolist() for p, v in fig2.items()},
    }
    return results, figures, data


def _toy_figure(w, density, fig1, x, fig2):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4))
    grid = np.linspace(0, 1, 400)
    target = sum(np.exp(-0.5 * ((grid - c) / BIMODAL_WIDTH) ** 2) for c in BIMODAL_MODES)
    a.plot(grid, target / np.trapezoid(target, grid), "k", label="p_R (target)")
    for p, color in (("I", "C0"), ("M", "C3")):
        mu, sd = fig1[p]
        a.plot(grid, np.exp(-0.5 * ((grid - mu) / sd) ** 2) / (sd * np.sqrt(2 * np.pi)), color, label=f"{p}-projection")
    a.set_xlabel("w")
    a.set_title("Fig. 10.1: bimodal target, one Gaussian", fontsize=9)
    a.legend(fontsize=8)
    s = np.linspace(0, 1, 200)
    ss, ww = np.meshgrid(s, s)
    b.contourf(ss, ww, -0.5 * ((ww - ridge(ss)) / RIDGE_WIDTH) ** 2 > -2, levels=1, cmap="Greys_r", alpha=0.6)
    for p, marker in (("I", "o"), ("M", "x")):
        b.plot(CLAMPED_SITUATIONS, fig2[p], marker, ms=9, mew=2, label=f"{p}-projection mean")
    b.set_xlabel("s (clamped)")
    b.set_ylabel("w")
    b.set_title("Fig. 10.2: non-concave target (light: reward ridge)", fontsize=9)
    b.legend(fontsize=8)
    fig.tight_layout()
    return fig


# ---------------------------------------------------------------------------------------------
# cannon (Fig. 10.3)


def cannon_config(mode: Mode, projection: str) -> tuple[vip.Config, vip.Params]:
    config = vip.Config(situation_dim=2, param_dim=2, capacity=mode.capacity, projection=projection)
    return config, vip.default_params(config, n_act=5.0, zero_penalty=10.0)


def vip_chunk_fn(problem: ContextualProblem, config: vip.Config, params: vip.Params):
    """``chunk(histories, keys) -> (histories, miss (trials,))``: 50 episodes of every trial (one
    estimate and one sample each) and the evaluation of the policy mean on the test situations."""
    keys_test = baselines.test_keys()
    eval_situations = baselines.situations(keys_test)

    def one(history, key):
        def body(h, k):
            return vip.step(k, h, problem.situation, problem.costs, config, params, 1)

        history, _ = jax.lax.scan(body, history, jax.random.split(key, EVAL_EVERY))
        estimates, _ = jax.vmap(lambda s: vip.update(history, s, config, params))(eval_situations)
        return history, baselines.mean_miss(keys_test, jnp.clip(estimates.mean, 0.0, 1.0))

    return jax.jit(jax.vmap(one))


def learn_cannon(mode: Mode, projection: str, seed: int, trials: int | None = None) -> np.ndarray:
    """Learning curves (trials, episodes/50) of mean miss distance (m), checkpointed per chunk."""
    trials = trials or mode.trials
    problem = baselines.cannon_problem()
    config, params = cannon_config(mode, projection)
    chunk = vip_chunk_fn(problem, config, params)
    n_chunks = mode.episodes // EVAL_EVERY
    one = vip.empty_history(config)
    state0 = {
        "histories": jax.tree.map(lambda a: np.broadcast_to(np.asarray(a), (trials, *a.shape)).copy(), one),
        "curve": np.zeros((trials, n_chunks), np.float32),
        "done": np.zeros((), np.int32),
    }
    trial_keys = jax.random.split(jax.random.PRNGKey(seed), trials)

    def step(state, _key):
        i = int(state["done"])
        keys = jax.vmap(lambda k: jax.random.fold_in(k, i))(trial_keys)
        histories, miss = chunk(state["histories"], keys)
        curve = np.array(state["curve"])
        curve[:, i] = np.asarray(miss)
        new = {"histories": jax.tree.map(np.asarray, histories), "curve": curve, "done": np.asarray(i + 1, np.int32)}
        return new, {"chunk": i, "median_miss": float(np.median(miss))}

    options = runloop.RunOptions(
        run_dir=RUNS / NAME / "cannon" / projection / mode.name / code_id(),
        iterations=n_chunks,
        checkpoint_every=1,
        resume=True,
        progress=False,
        cost_key=None,
        steps_key=None,
    )
    run_config = {"mode": mode.name, "projection": projection, "trials": trials, "seed": seed}
    result = runloop.run(jax.random.PRNGKey(seed), step, state0, options, config=run_config)
    return np.asarray(result.state["curve"])


def run_cannon(mode: Mode, seed: int, trials: int | None) -> tuple[dict, dict, dict]:
    trials = trials or mode.trials
    curves, wall = {}, {}
    for projection in ("I", "M"):
        t0 = time.perf_counter()
        curves[projection] = learn_cannon(mode, projection, seed, trials)
        wall[projection] = time.perf_counter() - t0
    # the baselines: one compiled program for all trials each (seconds; not checkpointed)
    keys = jax.random.split(jax.random.PRNGKey(seed + 1), trials)
    t0 = time.perf_counter()
    crkr_curve = jax.jit(jax.vmap(lambda k: baselines.crkr_cannon_trial(k, mode.episodes, capacity=mode.capacity)))(
        keys
    )
    curves["CRKR"] = np.asarray(crkr_curve.miss)[:, 1:]  # without the untrained point, as VIP's
    wall["CRKR"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    fd = jax.vmap(lambda k: baselines.fdpg_cannon_trial(k, mode.fd_episodes))(keys)
    wall["FD-PG"] = time.perf_counter() - t0
    fd_to = np.asarray(fd.episodes_to)  # (trials, 2): to 0.26 m, to 0.08 m; −1 never
    never = mode.fd_episodes + 1  # counted as one past the budget
    fd_to = np.where(fd_to < 0, never, fd_to)
    median = {p: np.median(c, axis=0) for p, c in curves.items()}
    final = {p: float(m[-1]) for p, m in median.items()}
    third = max(1, len(median["M"]) // 3)
    early = {p: float(np.mean(median[p][:third])) for p in ("M", "CRKR")}
    results = {
        "final": {p: final[p] for p in ("I", "M")},
        "final_I": final["I"],
        "final_M": final["M"],
        "final_crkr_vs_m": {p: final[p] for p in ("CRKR", "M")},
        "early_crkr_vs_m": early,
        "fd_episodes_to_m": float(np.median(fd_to[:, 0])),
        "fd_reached_m": bool(np.median(fd_to[:, 0]) < never),
    }
    episodes = np.arange(1, mode.episodes // EVAL_EVERY + 1) * EVAL_EVERY
    fd_median = np.median(np.asarray(fd.curve.miss), axis=0)
    fd_episodes = np.asarray(fd.curve.episodes[0])
    figures = {"vip_cannon": _cannon_figure(episodes, median, fd_episodes, fd_median)}
    data = {
        "episodes": episodes.tolist(),
        "median_miss": {p: m.tolist() for p, m in median.items()},
        "trial_final_miss": {p: c[:, -1].tolist() for p, c in curves.items()},
        "fd": {
            "episodes": fd_episodes.tolist(),
            "median_miss": fd_median.tolist(),
            "episodes_to": {"0.26": fd_to[:, 0].tolist(), "0.08": fd_to[:, 1].tolist()},
            "budget": mode.fd_episodes,
        },
        "crkr": {"bandwidth": baselines.CRKR_BANDWIDTH, "lambda": baselines.CRKR_LAMBDA},
        "wall_s": wall,
    }
    return results, figures, data


def _cannon_figure(episodes, median, fd_episodes, fd_median):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4))
    for p, color in (("I", "C0"), ("M", "C3"), ("CRKR", "C2")):
        ax.plot(episodes, median[p], color, label=f"{p if p == 'CRKR' else 'VIP, ' + p + '-projection'} (median)")
    for p, color in (("I", "C0"), ("M", "C3")):
        ax.axhline(PAPER_MISS[p], color=color, ls=":", lw=1, label=f"thesis final, {p} ({PAPER_MISS[p]} m)")
    ax.set_xlabel("episodes")
    ax.set_ylabel("mean miss distance on 20 test situations (m)")
    ax.set_yscale("log")
    ax.set_title("Fig. 10.3: cannon", fontsize=9)
    ax.legend(fontsize=7)
    bx.plot(fd_episodes[1:], fd_median[1:], "C1", label="finite-difference PG, 7 × 7 RBFs (median)")
    for p, color in (("I", "C0"), ("M", "C3")):
        bx.axhline(PAPER_MISS[p], color=color, ls=":", lw=1)
    bx.axvline(1e5, color="k", ls=":", lw=1, label="thesis: ~10⁵ episodes")
    bx.set_xscale("log")
    bx.set_yscale("log")
    bx.set_xlabel("episodes")
    bx.set_title("the thesis' policy-gradient baseline (needs ~10⁵ episodes)", fontsize=9)
    bx.legend(fontsize=7)
    fig.tight_layout()
    return fig


# ---------------------------------------------------------------------------------------------
# claims

CLAIMS = {
    "toy": table(
        ClaimSpec(
            "fig10.1-i-picks-a-mode",
            "bimodal target: the I-projection's mean lies on one mode (distance to the nearer mode, w units)",
            "on a mode",
            Holds(AtMost(BIMODAL_WIDTH, note="one mode's width")),
            ours="bimodal_I_mode_distance",
        ),
        ClaimSpec(
            "fig10.1-m-between",
            "bimodal target: the M-projection's mean lies between the modes (0.25, 0.7; midpoint 0.475)",
            0.475,
            Within(abs=0.1),
            ours="bimodal_M_mean",
        ),
        ClaimSpec(
            "fig10.1-m-straddles",
            "bimodal target: the M-projection covers both modes (std, w units), the I-projection one",
            "M broad, I narrow",
            Ordering(("M", "I"), relation=">", factor=2.0, fmt=".3f"),
            ours="bimodal_std",
        ),
        ClaimSpec(
            "fig10.2-ridge",
            "non-concave target, mean clamped at 6 situations: means on the reward ridge (of 6)",
            "I on the ridge, M off it",
            Ordering(("I", "M"), relation=">"),
            ours="ridge_on",
        ),
    ),
    "cannon": table(
        ClaimSpec(
            "fig10.3-i-final",
            "cannon: final mean miss distance of VIP (I-projection), median of trials (m)",
            PAPER_MISS["I"],
            Within(abs=0.04),
            ours="final_I",
        ),
        ClaimSpec(
            "fig10.3-m-final",
            "cannon: final mean miss distance of VIP with the M-projection, median of trials (m)",
            PAPER_MISS["M"],
            Within(abs=0.1),
            ours="final_M",
        ),
        ClaimSpec(
            "fig10.3-crkr-as-fast-as-m",
            "cannon: CRKR learns as fast as the M-projection (median miss over the first third, m; ≤ 1.25 × M's)",
            "CRKR ≈ M",
            Ordering(("CRKR", "M"), relation="<=", factor=1.25, fmt=".3f"),
            ours="early_crkr_vs_m",
        ),
        ClaimSpec(
            "fig10.3-crkr-worse",
            "cannon: CRKR ends worse than the M-projection (final miss, m)",
            "CRKR > M",
            Ordering(("CRKR", "M"), relation=">", fmt=".3f"),
            ours="final_crkr_vs_m",
        ),
        ClaimSpec(
            "fig10.3-fd-episodes",
            "cannon: episodes the finite-difference PG needs to reach the M-projection's final 0.26 m "
            "(median; budget + 1 if never)",
            1e5,
            Within(rel=0.5),
            ours="fd_episodes_to_m",
        ),
        ClaimSpec(
            "fig10.3-i-better",
            "cannon: the I-projection ends closer than the M-projection (final miss, m)",
            "I < M",
            Ordering(("I", "M"), relation="<", fmt=".3f"),
            ours="final",
        ),
    ),
}
CLAIMS["balance2"] = table(
    ClaimSpec(
        "fig10.4a-balanced",
        "2-link, one force: fraction of trials whose final policy mean balances (the lower of VIP-full's and "
        "VIP-diag's)",
        "balanced",
        Holds(AtLeast(0.75, note="15 of 20 trials")),
        ours="balanced_vip_min",
    ),
    ClaimSpec(
        "fig10.4a-full-beats-diag",
        f"2-link, F = {balance.FORCE_SCALE * balance.THESIS_FORCE:g} N·s: VIP-full ends above VIP-diag "
        "(final median reward)",
        "VIP-full > VIP-diag",
        Ordering(("VIP-full", "VIP-diag"), relation=">", fmt=".0f"),
        ours="fig10.4a_full_vs_diag",
    ),
    ClaimSpec(
        "fig10.4a-diag-like-cma",
        "2-link, one force: VIP-diag performs like CMA-ES (best so far): final cost ratio VIP-diag / CMA-ES",
        1.0,
        Within(abs=0.25),
        ours="fig10.4a_diag_over_cma",
    ),
    ClaimSpec(
        "fig10.4b-cma-fails",
        "2-link, noisy force known to VIP: VIP-diag ends far above CMA-ES's mean "
        "(final median reward; ≥ 2 × less cost)",
        "VIP ≫ CMA-ES",
        Ordering(("CMA-ES", "VIP"), relation="<", factor=2.0, fmt=".0f"),
        ours="fig10.4b_vip_vs_cma",
    ),
    ClaimSpec(
        "fig10.4b-like-noiseless",
        "2-link, noisy force: VIP-diag ends about as well as without noise (final cost ratio noisy / noiseless)",
        1.0,
        Within(abs=0.5),
        ours="fig10.4b_noisy_over_noiseless",
    ),
)
CLAIMS["balance2-multi"] = table(
    ClaimSpec(
        "fig10.5a-i-beats-m",
        "2-link, F ~ U[0, 25] N·s: the I-projection ends above the M-projection (final median reward at 10 forces)",
        "I > M",
        Ordering(("I", "M"), relation=">", fmt=".1f"),
        ours="fig10.5a_i_vs_m",
    ),
    ClaimSpec(
        "fig10.5a-gap",
        "2-link multi-force: relative gap (R_I − R_M)/|R_M| (thesis: (−51.2 + 62.1)/62.1 = 0.18)",
        (balance.PAPER_MULTI["I"] - balance.PAPER_MULTI["M"]) / abs(balance.PAPER_MULTI["M"]),
        Within(abs=0.1),
        ours="fig10.5a_gap",
    ),
    ClaimSpec(
        "fig10.5a-i-final",
        "2-link multi-force: final median reward of the I-projection (torque term as an integral, module _vip_balance)",
        balance.PAPER_MULTI["I"],
        Within(rel=0.5),
        ours="fig10.5a_i_thesis_units",
    ),
    ClaimSpec(
        "fig10.5a-joint-faster",
        "2-link multi-force: joint learning at least as fast as the mean of VIP-single runs "
        "(mean median reward over the first half)",
        "joint ≥ single",
        Ordering(("joint", "single"), relation=">=", fmt=".0f"),
        ours="fig10.5a_joint_vs_single",
    ),
)

CLAIMS["balance4"] = table(
    ClaimSpec(
        "fig10.5b-almost-all-balanced",
        "4-link, |F| = 25 N·s in 16 directions: fraction of the pushes the final policy mean balances "
        "(median of trials)",
        "almost all",
        Holds(AtLeast(0.8, note="13 of 16")),
        ours="fig10.5b_balanced_fraction",
    ),
    ClaimSpec(
        "fig10.6-strategies-differ",
        "4-link: different strategies for different pushes (distinct most-deflected joints at t = 0.6 s among the "
        "balanced pushes, trial 0)",
        "several",
        Holds(AtLeast(2)),
        ours="fig10.6_strategies",
    ),
)


def _balance_runner(run_fn, part: str):
    def run_part(mode: Mode, seed: int, trials: int | None, backend: str = "analytic"):
        bmode = balance.BALANCE_MODES[mode.name]
        if trials:
            bmode = dataclasses.replace(bmode, trials=trials)
        return run_fn(bmode, seed, RUNS / run_name(backend) / part / bmode.name / code_id(), backend)

    return run_part


def run_name(backend: str) -> str:
    """The runs' folder name on ``backend`` (``vip``, or ``vip-mjx``: checkpoints never mix)."""
    return on_backend(NAME, backend)


RUNNERS = {
    "toy": lambda mode, seed, trials, backend="analytic": run_toy(mode, seed),
    "cannon": lambda mode, seed, trials, backend="analytic": run_cannon(mode, seed, trials),
    "balance2": _balance_runner(balance.run_balance2, "balance2"),
    "balance2-multi": _balance_runner(balance.run_balance2_multi, "balance2-multi"),
    "balance4": _balance_runner(balance.run_balance4, "balance4"),
}


def run_parts(
    args: ExperimentArgs, parts: Iterable[str] = PARTS, mode: Mode | None = None, experiment: str = NAME
) -> Report:
    """Run the selected sub-experiments (``parts`` ⊆ :data:`PARTS`) and collect their claims.

    Raises:
      ValueError: an unknown part.
    """
    parts = check_parts(parts, PARTS, args.backend, MJX_PARTS)
    experiment = on_backend(experiment, args.backend)
    mode = mode or (QUICK if args.quick else FULL)
    claims, figures, data = [], {}, {"mode": mode.name, "parts": list(parts), "backend": args.backend}
    for p in parts:
        t0 = time.perf_counter()
        results, f, d = RUNNERS[p](mode, args.seed, args.trials, args.backend)
        claims += evaluate(CLAIMS[p], results)
        figures |= f
        data[p] = {**d, "part_wall_s": time.perf_counter() - t0}
    budgets = []
    if {"toy", "cannon"} & set(parts):
        budgets.append(f"cannon: {mode.trials} trials, {mode.episodes} episodes, history N = {mode.capacity}")
    if any(p.startswith("balance") for p in parts):
        b = balance.BALANCE_MODES[mode.name]
        episodes = b.chunks * b.estimates * balance.SAMPLES
        budgets.append(
            f"balancing: {args.trials or b.trials} trials, {episodes} episodes ({b.chunks} × {b.estimates} estimates × "
            f"{balance.SAMPLES} samples), history N = {b.capacity}, VIP-single {b.single_forces} forces × "
            f"{b.single_trials} trial(s); 4-link {b.chunks4 * b.estimates * balance.SAMPLES} episodes"
        )
    summary = (
        f"Mode `{mode.name}` ({'; '.join(budgets)}); backend `{args.backend}`; parts {', '.join(parts)}. "
        "Timings are indicative (the device is in the header; the CPU is a shared 2-core machine)."
    )
    return Report(
        experiment=experiment, quick=mode.quick, claims=claims, summary_md=summary, figures=figures, data=data
    )


def run(args: ExperimentArgs) -> Report:
    return run_parts(args, PARTS if args.backend == "analytic" else MJX_PARTS)


def _part_runner(part: str):
    def run_part(args: ExperimentArgs) -> Report:
        return run_parts(args, (part,), experiment=f"{NAME}-{part}")

    return run_part


register(
    Experiment(
        name=NAME,
        description="VIP (I- vs M-projection): toy projections and the cannon (thesis Ch. 10)",
        run=run,
        source="thesis Ch. 10 §10.5 (Figs. 10.1–10.3)",
        backends=BACKENDS,  # on mjx the balancing parts only (the toy and the cannon have no physics)
    )
)
for _part in PARTS:
    register(
        Experiment(
            name=f"{NAME}-{_part}",
            description=f"VIP reproduction, sub-experiment {_part!r} only",
            run=_part_runner(_part),
            source="thesis Ch. 10 §10.5",
            backends=BACKENDS if _part in MJX_PARTS else ("analytic",),
        )
    )
