"""Reproduction ``cgb-bandit``: Kroemer et al. (2010) Sec. 4.1, the 1-D continuum-armed-bandit benchmark.

CGB (4 equispaced initial points, 55 trials) and the baselines UCBC (10 intervals), CAB1 and
Zooming (1000 trials) on the same 100 random spline reward functions of task ``bandit-1d``
(:mod:`tasks.bandit_1d`), observations with uniform noise of width 0.1 clipped to [0, 1].

Claims (seed Sec. 4.1.2, Table 1, Fig. 8; spec §6.1, §7 items 1–2):

* Table 1 — mean reward over the first 50 trials: CGB 0.9122, UCBC 0.6419, Zooming 0.6065,
  CAB1 0.4987, and that ordering.
* "The 97.5% exploitation mark was reached by the CGB policy on average at the 33rd trial";
  the convergence criterion μ(x*) > the largest merit of the other candidates "on average at
  the 37th trial".
* "Apart from our proposed policy, Zooming was the most successful over the 1000 trials"; the
  discretising baselines are still below the optimum after 1000 trials (Fig. 8), while CGB
  reaches it within 55.
* "In several trials, the reward function had two distinct peaks with near-optimal rewards,
  and the CGB policy converged onto both."

The reward of a trial is the **expected** reward f̄(x) = E[clip(f(x) + ε, 0, 1)] of the chosen
arm (closed form, :func:`tasks.bandit_1d.expected_reward`): the seed's Fig. 8 plots "expected
rewards" with the "maximum expected reward given the noise" (0.9875) as a dashed line, and
Table 1's "mean reward" is the mean of that curve over the first 50 trials.

Bands: the texts leave the spline family (degree, knots, normalisation), CGB's σ_s² and ℓ, and
every baseline constant but UCBC's 10 intervals open, so numbers are compared within ±0.05
(CGB: it is near the ceiling 0.9875, where these choices matter least) and ±0.10 (baselines:
their tuning is unknown; 0.1 is a fifth of the span between random play ≈ 0.5 and the
optimum); the trial counts within ±5 trials. The ordering claims carry the comparison.

**Chosen** (the texts are silent):

* Trials: CGB's 4 initial points are its trials 1–4 (the seed's Table 1 counts them as its
  "initialization run time"), then 51 decisions of Algorithm 1: 55 trials in all. Means over
  the first 50 trials include them.
* CGB: the library defaults of :mod:`mpjax.grasping.cgb` (σ_a = 0.75, c = 1, ℓ = 0.1) and a GP
  noise variance σ_s² = 0.1² — the noise *width* as a standard deviation, the spec's robot value
  — rather than the noise-matched 0.1²/12 (spec §2.2 [P]). Both give the same rewards (≈ 0.92 in
  the first 50 trials); with the noise-matched value σ(x*) falls below 2.5 % of M after one or
  two revisits, so the exploitation mark comes around trial 10, far from the seed's 33; with
  σ_s² = 0.1² it comes near 30. The full run also reports the noise-matched variant (data only).
* Exploitation and convergence "on average at trial n": per function, the first trial whose
  decision has μ(x*)/M(x*) ≥ 0.975, respectively meets the criterion
  (:func:`mpjax.grasping.cgb.converged`); averaged over functions, a function that never gets
  there counts as trial 56. Reported beside: the median, the trial where the mean exploitation
  curve crosses 0.975, and the first trial from which the criterion holds to the end.
* Baseline tuning ("each policy was tuned to achieve high rewards"): on 100 held-out functions
  (another key), each baseline's exploration constant is chosen from a grid by the mean expected
  reward over the full 1000 trials (the baselines' experiment length, which they are not told):
  UCB1's c for UCBC and CAB1 (CAB1 also the arm-count scale a), Zooming's radius constant c_r.
  The grid's results on the evaluation functions are reported too (data ``tuning``): with the
  references' constants (UCB1 c = 2, KSU c_r = 8) all three baselines stay near random play
  (first-50 means 0.48–0.54, the level of the paper's CAB1); the low noise makes near-greedy
  constants best over 1000 trials (UCBC and CAB1 pick the grid's smallest c).
* Repeats: each baseline runs 2 independent noise/arm-sampling repeats per function (1 in
  ``--quick``); CGB one (it is deterministic given the observed rewards).
* Two-peak functions: ≥ 2 local maxima of f with f ≥ 0.95 more than 0.1 apart; CGB "converged
  onto both" when at least 3 of its last 20 actions lie within 0.05 of each.
* ``--trials N`` sets the number of reward functions (default 100; ``--quick``: 10 functions,
  tuning on 10 held-out ones, no noise-matched variant).
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np

from mpjax.grasping import bandits, cgb
from mpjax.host.claims import REST, AtLeast, ClaimSpec, Holds, Ordering, Within, evaluate, table
from mpjax.host.report import Report
from tasks import bandit_1d
from tasks.experiments import Experiment, ExperimentArgs, register

NAME = "cgb-bandit"
PAPER = {"CGB": 0.9122, "UCBC": 0.6419, "Zooming": 0.6065, "CAB1": 0.4987, "exploit_trial": 33, "converge_trial": 37}
CGB_TRIALS = 55  # seed Sec. 4.1.1: "All four methods were initially run for 55 trials"
BASELINE_TRIALS = 1000  # "CAB1, UCBC, and Zooming methods extended to 1000 trials"
TABLE_TRIALS = 50  # Table 1: "the first 50 grasp attempts"
N_INIT = 4  # "initialized with 4 equispaced points"
EXPLOIT = 0.975
GP_NOISE_VAR = 0.1**2  # chosen (module docstring); cgb's default is the noise-matched 0.1²/12
GRIDS = {  # the references' constants first (UCB1: c = 2; KSU: c_r = 8), then smaller ones
    "ucbc": {"exploration": (2.0, 1.0, 0.5, 0.2, 0.1, 0.05, 0.02, 0.005)},
    "cab1": {"exploration": (2.0, 0.5, 0.1, 0.02, 0.005), "arm_scale": (0.5, 1.0, 2.0, 4.0)},
    "zooming": {"radius_constant": (8.0, 2.0, 0.5, 0.2, 0.1, 0.05, 0.02, 0.01)},
}
# the references' own constants (UCB1's c = 2 in Auer et al. 2002, Kleinberg's a = 1, KSU's c_r = 8)
REFERENCE_CONSTANTS = {
    "UCBC": {"exploration": 2.0},
    "CAB1": {"exploration": 2.0, "arm_scale": 1.0},
    "Zooming": {"radius_constant": 8.0},
}
ORDER = ("CGB", "UCBC", "Zooming", "CAB1")
MAX_REWARD = bandit_1d.max_expected_reward()  # the dashed line of Fig. 8: 0.9875

# The claims, read from the reported data (:func:`run`): ``first50``, ``mean1000`` and
# ``last100_of_1000`` map each policy to its mean expected reward; ``cgb`` holds CGB's statistics.
CLAIMS = table(
    (
        ClaimSpec(
            f"table1-{k.lower()}",
            f"{k}: mean expected reward, first 50 trials",
            PAPER[k],
            Within(abs=tol),
            ours=("first50", k),
            miss_reason=lambda r, k=k: _untuned_reason(r, k),
        )
        for k, tol in (("CGB", 0.05), ("UCBC", 0.10), ("Zooming", 0.10), ("CAB1", 0.10))
    ),
    ClaimSpec(
        "table1-order",
        "first-50 mean reward: CGB > UCBC > Zooming > CAB1",
        "0.9122 > 0.6419 > 0.6065 > 0.4987",
        Ordering(ORDER),
        ours="first50",
        shown=lambda r: " > ".join(
            f"{k} {r['first50'][k]:.4f}" for k in sorted(r["first50"], key=lambda k: -r["first50"][k])
        ),
    ),
    ClaimSpec(
        "sec4.1.2-exploitation",
        "CGB: trial of first μ/M ≥ 97.5 % (mean over functions)",
        PAPER["exploit_trial"],
        Within(abs=5),
        ours=("cgb", "exploit_first_mean"),
        miss_reason=lambda r: (
            "'on average at trial n' read as the mean of per-function first trials "
            f"({r['cgb']['exploit_first_mean']:.1f}, "
            f"median {r['cgb']['exploit_first_median']:.0f}); the mean exploitation curve crosses 97.5 % at trial "
            f"{r['cgb']['mean_exploitation_crosses']} (paper 33); both depend on σ_s² (not given; ours "
            f"{r['cgb']['gp_noise_var']:.3g})"
        ),
    ),
    ClaimSpec(
        "sec4.1.2-convergence",
        "CGB: trial of first μ(x*) > merit of the other maxima (mean over functions)",
        PAPER["converge_trial"],
        Within(abs=5),
        ours=("cgb", "converged_first_mean"),
        miss_reason=lambda r: (
            f"the criterion first holds at {r['cgb']['converged_first_mean']:.1f} on average but holds to the end only "
            f"from {r['cgb']['converged_stays_mean']:.1f} (paper 37; {r['cgb']['converged_never']} of "
            f"{r['n_functions']} functions never meet it); which reading the paper used is not stated"
        ),
    ),
    ClaimSpec(
        "sec4.1.2-zooming-best-1000",
        "over 1000 trials Zooming is the best baseline (mean expected reward)",
        "Zooming best",
        Ordering(("Zooming", REST), fmt=".4f"),
        ours="mean1000",
    ),
    ClaimSpec(
        "fig8-baselines-below-cgb",
        "after 1000 trials (last 100) every baseline is below CGB at trials 51–55",
        f"below CGB (max possible {MAX_REWARD:.4f})",
        Ordering(("CGB", REST)),
        ours=lambda r: r["last100_of_1000"] | {"CGB": r["cgb"]["trials51_55"]},
        shown=lambda r: (
            ", ".join(f"{k} {v:.4f}" for k, v in r["last100_of_1000"].items()) + f"; CGB {r['cgb']['trials51_55']:.4f}"
        ),
    ),
    ClaimSpec(
        "sec4.1.2-two-peaks",
        "on several two-peak functions CGB converges onto both near-optimal peaks",
        "several",
        Holds(AtLeast(2)),
        ours=("cgb", "converged_onto_both"),
        shown="{cgb[converged_onto_both]} of {cgb[two_peak_functions]} two-peak functions (of {n_functions})",
    ),
)


def _untuned_reason(results, label: str) -> str:
    """Why a baseline's first-50 mean misses: the paper's tuning is unknown; its score with the
    references' constants (the first grid point) beside the tuned one."""
    if label == "CGB":
        return ""
    wanted = REFERENCE_CONSTANTS[label]
    reference = next(g for g in results["tuning"][label] if all(g[k] == v for k, v in wanted.items()))
    constants = ", ".join(f"{k} = {v:g}" for k, v in wanted.items())
    tuned = ", ".join(f"{k} = {v:g}" for k, v in results["tuned"][label].items())
    return (
        f"tuned here ({tuned}): {results['first50'][label]:.3f}; with the references' constants ({constants}) "
        f"{reference['eval_mean_first50']:.3f} — the paper's {PAPER[label]} matches untuned play; "
        "its tuning is not given"
    )


# ---------------------------------------------------------------------------------------
# Baselines: one compiled call runs a grid of parameters × a set of functions × 1000 trials


def _grid(name: str) -> tuple[list[dict], object]:
    """The tuning grid of ``name`` as a list of overrides and the stacked Params (G leading)."""
    b = bandits.get(name)
    config = b.config_cls()
    keys = list(GRIDS[name])
    values = np.meshgrid(*[np.asarray(GRIDS[name][k]) for k in keys], indexing="ij")
    combos = zip(*[v.ravel() for v in values], strict=True)
    points = [dict(zip(keys, map(float, combo), strict=True)) for combo in combos]
    stacked = jax.tree_util.tree_map(lambda *a: jnp.stack(a), *[b.default_params(config, **p) for p in points])
    return points, stacked


def _baseline_study(name: str, task_config, n_trials: int):
    """``study(params (G,…), fns (F,…), key) -> expected rewards (G, F, T)``, jitted once."""
    b = bandits.get(name)
    config = b.config_cls()

    def one(params, fn, key):
        def pull(k, action):
            x = action[0]
            return bandit_1d.observe(k, task_config, fn, x), bandit_1d.expected_reward(task_config, fn, x)

        _, trace = bandits.simulate(
            key,
            lambda k, s: b.ask(k, config, params, s),
            lambda s, a, r: b.tell(config, params, s, a, r),
            b.init(config, params),
            pull,
            n_trials,
        )
        return trace["expected"]

    def study(params, fns, key):
        keys = jax.random.split(key, jax.tree_util.tree_leaves(fns)[0].shape[0])
        over_functions = jax.vmap(one, in_axes=(None, 0, 0))
        return jax.vmap(over_functions, in_axes=(0, None, None))(params, fns, keys)

    return jax.jit(study)


def _run_baselines(task_config, fns_tune, fns_eval, key, n_repeats: int) -> tuple[dict, dict, dict]:
    curves, tuned, tuning = {}, {}, {}
    for i, name in enumerate(("ucbc", "cab1", "zooming")):
        label = bandits.get(name).name
        points, params = _grid(name)
        study = _baseline_study(name, task_config, BASELINE_TRIALS)
        k_tune, k_eval = jax.random.split(jax.random.fold_in(key, i))
        t0 = time.perf_counter()
        score = np.asarray(study(params, fns_tune, k_tune)).mean(axis=(1, 2))  # (G,) 1000-trial means
        best = int(np.argmax(score))
        runs = [np.asarray(study(params, fns_eval, k)) for k in jax.random.split(k_eval, n_repeats)]
        ev = np.stack(runs, axis=1)  # (G, R, F, T)
        curves[label] = ev[best].reshape(-1, BASELINE_TRIALS)  # (R·F, T)
        tuned[label] = points[best]
        tuning[label] = [
            {
                **p,
                "tune_mean_1000": float(score[g]),
                "eval_mean_first50": float(ev[g][..., :TABLE_TRIALS].mean()),
                "eval_mean_1000": float(ev[g].mean()),
            }
            for g, p in enumerate(points)
        ]
        tuning[label + "_wall_s"] = time.perf_counter() - t0
    return curves, tuned, tuning


# ---------------------------------------------------------------------------------------
# CGB: one compiled call runs all functions (vmap) through the 51 decisions (scan)


def _cgb_setup(noise_var: float):
    config = cgb.Config(n_dims=1, capacity=CGB_TRIALS)
    params = cgb.default_params(config, 0.0, 1.0, noise_var=noise_var)
    return config, params


def _cgb_study(task_config, noise_var: float):
    config, params = _cgb_setup(noise_var)
    x0 = jnp.linspace(0.0, 1.0, N_INIT)[:, None]  # 4 equispaced initial points

    def one(fn, key):
        k0, k = jax.random.split(key)
        y0 = bandit_1d.observe(k0, task_config, fn, x0[:, 0])
        state = cgb.init(config, params, x0, y0)

        def body(s, kk):
            k_ask, k_pull = jax.random.split(kk)
            action, info = cgb.ask(k_ask, config, params, s)
            r = bandit_1d.observe(k_pull, task_config, fn, action[0])
            out = {
                "action": action[0],
                "expected": bandit_1d.expected_reward(task_config, fn, action[0]),
                "exploitation": info["exploitation"],
                "converged": info["converged"],
                "n_maxima": info["n_maxima"],
            }
            return cgb.tell(config, params, s, action, r), out

        _, trace = jax.lax.scan(body, state, jax.random.split(k, CGB_TRIALS - N_INIT))
        trace["expected"] = jnp.concatenate([bandit_1d.expected_reward(task_config, fn, x0[:, 0]), trace["expected"]])
        trace["action"] = jnp.concatenate([x0[:, 0], trace["action"]])
        return trace

    def study(fns, key):
        keys = jax.random.split(key, jax.tree_util.tree_leaves(fns)[0].shape[0])
        return jax.vmap(one)(fns, keys)

    return jax.jit(study)


def _first_trial(flags: np.ndarray) -> np.ndarray:
    """(F,) the trial number (1-based, counting the initial points) of the first decision with the
    flag set; CGB_TRIALS + 1 if never."""
    hit = flags.any(axis=1)
    return np.where(hit, flags.argmax(axis=1) + N_INIT + 1, CGB_TRIALS + 1)


def _stays(flags: np.ndarray) -> np.ndarray:
    """(F,) the first trial from which the flag holds to the end; CGB_TRIALS + 1 if it fails at the end."""
    tail = np.flip(np.cumprod(np.flip(flags, axis=1), axis=1), axis=1).astype(bool)
    return _first_trial(tail)


def _decision_time(task_config, fn, noise_var: float, n_repeats: int = 5) -> float:
    """Median seconds of one jitted CGB decision with 54 samples (the seed's "computation time")."""
    config, params = _cgb_setup(noise_var)
    x = jnp.linspace(0.0, 1.0, CGB_TRIALS - 1)[:, None]
    state = cgb.init(config, params, x, bandit_1d.reward(task_config, fn, x[:, 0]))
    ask = jax.jit(lambda k, s: cgb.ask(k, config, params, s)[0])
    key = jax.random.PRNGKey(0)
    jax.block_until_ready(ask(key, state))
    times = []
    for _ in range(n_repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(ask(key, state))
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def _two_peaks(task_config, fns, actions: np.ndarray) -> tuple[int, int]:
    """(functions with two near-optimal peaks, those of them where CGB's last 20 actions visit both)."""
    grid = np.linspace(0.0, 1.0, 1025)
    f = np.asarray(jax.vmap(lambda fn: bandit_1d.reward(task_config, fn, jnp.asarray(grid)))(fns))
    n_two = n_both = 0
    for i in range(f.shape[0]):
        fi = f[i]
        is_max = np.r_[fi[0] > fi[1], (fi[1:-1] >= fi[:-2]) & (fi[1:-1] > fi[2:]), fi[-1] > fi[-2]]
        peaks = grid[is_max & (fi >= 0.95)]
        if len(peaks) < 2 or peaks.max() - peaks.min() <= 0.1:
            continue
        n_two += 1
        top = peaks[np.argsort(-fi[np.isin(grid, peaks)])]
        p1 = top[0]
        p2 = next(p for p in top[1:] if abs(p - p1) > 0.1)
        last = actions[i, -20:]
        if np.sum(np.abs(last - p1) < 0.05) >= 3 and np.sum(np.abs(last - p2) < 0.05) >= 3:
            n_both += 1
    return n_two, n_both


# ---------------------------------------------------------------------------------------


def run(args: ExperimentArgs) -> Report:
    quick = args.quick
    n_fns = args.trials or (10 if quick else bandit_1d.N_FUNCTIONS)
    n_repeats = 1 if quick else 2
    task_config = bandit_1d.default_config()
    key = jax.random.PRNGKey(args.seed)
    k_fns, k_tune_fns, k_base, k_cgb = jax.random.split(key, 4)
    fns = bandit_1d.sample_functions(k_fns, n_fns, task_config)
    fns_tune = bandit_1d.sample_functions(k_tune_fns, n_fns, task_config)
    data: dict = {"n_functions": n_fns, "baseline_repeats": n_repeats}

    curves, data["tuned"], data["tuning"] = _run_baselines(task_config, fns_tune, fns, k_base, n_repeats)
    t0 = time.perf_counter()
    trace = jax.tree_util.tree_map(np.asarray, _cgb_study(task_config, GP_NOISE_VAR)(fns, k_cgb))
    data["cgb_wall_s"] = time.perf_counter() - t0
    curves["CGB"] = trace["expected"]  # (F, 55)
    data |= _reward_means(curves)
    data["cgb"] = _cgb_statistics(task_config, fns, trace, data["first50"]["CGB"])
    if not quick:  # sensitivity: the spec's noise-matched GP noise variance
        data["cgb_noise_matched"] = _noise_matched(task_config, fns, k_cgb)
    data["baseline_mean_curves"] = {k: curves[k].mean(axis=0).tolist() for k in ("UCBC", "CAB1", "Zooming")}
    return Report(
        experiment=NAME,
        quick=quick,
        claims=evaluate(CLAIMS, data),
        summary_md=_summary(data, quick),
        figures={"fig8_reward": _figure(curves, data["cgb"], MAX_REWARD)},
        data=data,
    )


def _reward_means(curves: dict) -> dict:
    """Mean expected rewards per policy: over the first 50 trials, over 1000 and the last 100 of them."""
    baselines = ("UCBC", "CAB1", "Zooming")
    return {
        "first50": {k: float(c[:, :TABLE_TRIALS].mean()) for k, c in curves.items()},
        "mean1000": {k: float(curves[k].mean()) for k in baselines},
        "last100_of_1000": {k: float(curves[k][:, -100:].mean()) for k in baselines},
    }


def _cgb_statistics(task_config, fns, trace: dict, first50: float) -> dict:
    """CGB's rewards, exploitation and convergence trials, two-peak functions (trace: (F, …) per trial)."""
    rewards = trace["expected"]  # (F, 55)
    exploit_first = _first_trial(trace["exploitation"] >= EXPLOIT)
    conv_first, conv_stays = _first_trial(trace["converged"]), _stays(trace["converged"])
    mean_exploit = trace["exploitation"].mean(axis=0)
    crossing = int(np.argmax(mean_exploit >= EXPLOIT)) + N_INIT + 1 if (mean_exploit >= EXPLOIT).any() else None
    n_two, n_both = _two_peaks(task_config, fns, trace["action"])
    return {
        "first50": first50,
        "mean55": float(rewards.mean()),
        "trials51_55": float(rewards[:, -5:].mean()),
        "exploit_first_mean": float(exploit_first.mean()),
        "exploit_first_median": float(np.median(exploit_first)),
        "exploit_never": int(np.sum(exploit_first > CGB_TRIALS)),
        "mean_exploitation_crosses": crossing,
        "converged_first_mean": float(conv_first.mean()),
        "converged_first_median": float(np.median(conv_first)),
        "converged_stays_mean": float(conv_stays.mean()),
        "converged_never": int(np.sum(conv_first > CGB_TRIALS)),
        "converged_at_end": float(trace["converged"][:, -1].mean()),
        "two_peak_functions": n_two,
        "converged_onto_both": n_both,
        "gp_noise_var": GP_NOISE_VAR,
        "decision_time_s": _decision_time(task_config, jax.tree_util.tree_map(lambda a: a[0], fns), GP_NOISE_VAR),
        "mean_curve": rewards.mean(axis=0).tolist(),
        "mean_exploitation": mean_exploit.tolist(),
        "fraction_converged": trace["converged"].mean(axis=0).tolist(),
    }


def _noise_matched(task_config, fns, key) -> dict:
    """CGB with the noise-matched GP noise variance w²/12 (full run only; data, no claim)."""
    alt = jax.tree_util.tree_map(np.asarray, _cgb_study(task_config, bandit_1d.NOISE_WIDTH**2 / 12)(fns, key))
    return {
        "gp_noise_var": bandit_1d.NOISE_WIDTH**2 / 12,
        "first50": float(alt["expected"][:, :TABLE_TRIALS].mean()),
        "exploit_first_mean": float(_first_trial(alt["exploitation"] >= EXPLOIT).mean()),
        "converged_first_mean": float(_first_trial(alt["converged"]).mean()),
    }


def _summary(data: dict, quick: bool) -> str:
    c = data["cgb"]
    lines = [
        f"{data['n_functions']} reward functions{' (quick)' if quick else ''}; baselines "
        f"{data['baseline_repeats']} repeat(s) per function, 1000 trials; CGB 55 trials (4 initial points).",
        "",
        "| policy | first 50 (paper) | mean over 1000 | last 100 of 1000 | tuned constants |",
        "|---|---|---|---|---|",
        f"| CGB | {c['first50']:.4f} ({PAPER['CGB']}) | — | trials 51–55: {c['trials51_55']:.4f} | "
        f"σ_s² = {c['gp_noise_var']:g} |",
    ]
    for k in ("UCBC", "Zooming", "CAB1"):
        lines.append(
            f"| {k} | {data['first50'][k]:.4f} ({PAPER[k]}) | {data['mean1000'][k]:.4f} | "
            f"{data['last100_of_1000'][k]:.4f} | {data['tuned'][k]} |"
        )
    lines += [
        "",
        f"CGB exploitation ≥ 97.5 %: first at trial {c['exploit_first_mean']:.1f} on average (median "
        f"{c['exploit_first_median']:.0f}, never {c['exploit_never']}); the mean exploitation curve crosses "
        f"97.5 % at trial {c['mean_exploitation_crosses']}. Convergence criterion: first met at trial "
        f"{c['converged_first_mean']:.1f} on average (median {c['converged_first_median']:.0f}, never "
        f"{c['converged_never']}); holding from then on: trial {c['converged_stays_mean']:.1f}; converged at "
        f"trial 55: {c['converged_at_end']:.0%}.",
        f"Two near-optimal peaks: {c['two_peak_functions']} functions; CGB visits both in its last 20 trials "
        f"on {c['converged_onto_both']}.",
        f"One CGB decision with 54 samples (jitted, this machine): {c['decision_time_s'] * 1e3:.1f} ms "
        "(seed: 2.9 s in Matlab, sequential search).",
    ]
    if "cgb_noise_matched" in data:
        m = data["cgb_noise_matched"]
        lines.append(
            f"Sensitivity, σ_s² = {m['gp_noise_var']:.2e} (noise-matched): first-50 reward {m['first50']:.4f}, "
            f"exploitation mark at trial {m['exploit_first_mean']:.1f}, convergence at {m['converged_first_mean']:.1f}."
        )
    return "\n".join(lines)


def _figure(curves: dict, cgb_data: dict, best: float):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    ax = axes[0]
    for name in ("UCBC", "CAB1", "Zooming", "CGB"):
        mean = curves[name].mean(axis=0)
        trials = np.arange(1, len(mean) + 1)
        if name != "CGB":  # the seed's curves are "filtered for clarity": a centred running mean of 9
            mean = np.convolve(np.pad(mean, 4, mode="edge"), np.ones(9) / 9, mode="valid")
        ax.plot(trials, mean, label=name, lw=2 if name == "CGB" else 1.2)
    ax.axhline(best, ls="--", color="k", lw=0.8, label="max expected reward")
    ax.set(xscale="log", xlabel="trial", ylabel="expected reward (mean over functions)", ylim=(0.4, 1.0))
    ax.set_title("reward vs trial (Fig. 8)")
    ax.legend(loc="lower right")
    ax = axes[1]
    trials = np.arange(N_INIT + 1, CGB_TRIALS + 1)
    ax.plot(trials, cgb_data["mean_exploitation"], label="mean μ/M of the chosen arm")
    ax.plot(trials, cgb_data["fraction_converged"], label="fraction meeting the convergence test")
    ax.axhline(EXPLOIT, ls=":", color="k", lw=0.8)
    ax.set(xlabel="trial", ylim=(0.0, 1.02), title="CGB exploitation and convergence")
    ax.legend(loc="lower right")
    fig.tight_layout()
    return fig


register(
    Experiment(
        name=NAME,
        description="CGB vs UCBC, CAB1, Zooming on 100 random 1-D spline bandits: Table 1, Fig. 8",
        run=run,
        source="Kroemer et al. 2010 Sec. 4.1 (Table 1, Fig. 8)",
    )
)
