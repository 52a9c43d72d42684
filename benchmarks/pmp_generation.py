"""Benchmark ``pmp-generation``: one generation of PMP learning (CMA-ES + AICO + noisy rollouts) as one call.

Work unit: one generation of the thesis' PMP learner (Ch. 8, Fig. 8.2): CMA-ES samples λ
normalised parameter vectors z ∈ [0, 1]^D, each is mapped to θ (:func:`mpjax.planning.pmp.from_normalized`),
planned by AICO, its controller executed in n noisy rollouts on the task, its cost the mean
extrinsic cost, and CMA-ES updates — ``base.generation`` with the evaluation of
:func:`mpjax.planning.pmp.make_evaluate`, bounds [0, 1] (``"clip"``), σ₀ = 0.1, default
active CMA (float32). Ours: ``jax.jit(generation)`` (``ours_s``: median of ≥ 5 calls on the
same carry and key, compile time apart, ``compile_s``); ``episodes_per_s`` = λ·n / time. The
**batched** rows: T independent trials, ``jit(vmap(generation))`` over T carries (``base.start``
with T keys), T·λ·n episodes per call.

Peer, same process: the same generation orchestrated from Python — pycma
(``cma.CMAEvolutionStrategy`` at the same mean, σ₀ = 0.1, ``popsize`` λ, ``bounds`` [0, 1],
its default boundary handling) ``ask()`` → for each sample separately one call of a jitted
single-sample ``plan + n rollouts`` function (``make_evaluate`` at λ = 1, compiled once:
``peer_compile_s``; its key folded in from the sample index inside the call, so the host
only dispatches one call per sample and reads back one (2,) array: cost, AICO iterations) →
``tell`` (non-finite costs rank worst, as in ``base.sanitize``). ``peer_s`` is the
median of ≥ 5 generations of one pycma run (one untimed warm-up generation). Batched rows:
pycma runs trials one at a time, so ``peer_s`` = T × the single-trial generation time
(extrapolated). ``ratio`` = peer_s / ours_s.

Two effects besides dispatch separate the two: with ``plan_batching="vmap"`` AICO's
``lax.while_loop`` runs all λ plans in lock-step until the last one stops
(``aico_iterations_max``; the peer's samples each stop at their own
``peer_aico_iterations_mean``) — ``"map"`` (``lax.map``, the default on the CPU:
:func:`mpjax.planning.aico.map_problems`) plans them one after another, each stopping at its
own count; every row names its batching, and on the CPU a single-trial 4-link row with the
other one (ours only) shows the difference — and the peer's samples come from a pycma run
whose distribution moves a little over its timed generations while ours re-times the first
generation. ``aico_iterations_mean/max`` and ``nonfinite_plans`` are of ours' first-generation
samples (one extra untimed call).

Problems:

* ``via-point`` (thesis §8.8, Table 8.4 bounds): task ``via-point`` (σ = 20 control noise),
  n = 20 rollouts per sample, D = 8, λ = 10 (CMA's default 4 + ⌊3 ln D⌋), mean z = 0.5,
  AICO's default config and ``aico.default_params(2)``; start x₀ = 0, final state [1, 0];
  batched T = 15 (the thesis' trials). As ``tasks.experiments.pmp_via_point``'s learner.
* ``balance-4link`` (thesis §8.7.2, Table 8.7 bounds): task ``balance-4link`` (σ = 10 N·m,
  25 N·s push), n = 1, D = 29, λ = 14, ``aico.Config(max_iterations=50)``,
  ``aico.default_params(8, damping=0.5, tolerance=1e-3)``, torque limits ±τ_max (w_u = 10⁻²)
  and joint ranges shrunk by 0.05 rad (w_x = 10⁴), x₀ = ``task.reset(PRNGKey(0)).x`` (the
  post-push state), final state 0, planning model = the task's own integrator; the CMA mean is
  the normalised hand-set θ₀ (d₁ = 0.5 s, g₁ = [0, 0.2, −0.3, 0], log₁₀ r = 2 per angle and 0
  per velocity, log₁₀ h = −5). In float32 some of its plans reject non-finite AICO iterations
  (``nonfinite_plans``; see the ``aico`` benchmark on float32 here). On the CPU one generation
  takes seconds, so it runs with the minimum 5 repeats and only the single-trial row; on a GPU
  also batched T = 20 (the thesis' 4-link trials), and the peer is timed per sample (λ × the
  median single-sample call; a whole Python-orchestrated generation there takes minutes).
* ``balance-4link float64`` (GPU only, ours only): the same in float64 (task, plans, search),
  where AICO's ``sweep="auto"`` runs the parallel-in-time sweeps (float32 runs the sequential
  square-root form); how ``pmp-balance4`` learns on a GPU. Its full study at c597b7a on an H100:
  214 such generations of 20 trials in 357 s, compilation included.

``--quick``: via-point only, λ = 4, n = 4 rollouts, batched T = 3. ``--sizes`` replaces the
batched rows' trial counts T.
"""

from __future__ import annotations

import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np

from mpjax.host.bench import MIN_REPEATS, Benchmark, register, row, time_jax, time_python
from mpjax.planning import aico, pmp
from mpjax.search import base, cmaes

SIGMA0 = 0.1  # thesis §8.5: PMP exploration rate
VIA_TRIALS = 15  # thesis Fig. 8.4
BALANCE_TRIALS = 20  # thesis Fig. 8.9
QUICK = dict(popsize=4, rollouts=4, trials=3)


@dataclasses.dataclass(frozen=True)
class Setup:
    """One problem: the batched evaluation, its problem record, the CMA mean and sizes."""

    name: str
    evaluate: object  # evaluate(key, Z (λ, D), problem) -> (costs (λ,), plans)
    problem: pmp.Problem
    mean: np.ndarray  # (D,) normalised
    rollouts: int
    popsize: int | None  # None: CMA's default
    plan_batching: str = "auto"  # aico.map_problems: "auto" = map on the CPU, vmap elsewhere


def via_point(rollouts: int = 20, popsize: int | None = None, mesh=None) -> Setup:
    """``mesh``: passed to :func:`mpjax.planning.pmp.make_evaluate` (the ``scaling`` benchmark)."""
    from tasks import registry

    task = registry.make("via-point")
    cfg = pmp.Config(n_state=2, n_control=1, n_steps=task.config.horizon, dt=task.config.dt)
    bounds = pmp.via_point_task_bounds(cfg)
    dynamics = lambda x, u: task.advance(task.derivative, x, u)  # noqa: E731  (the true model)
    ev = pmp.make_evaluate(task, cfg, bounds, aico.Config(), aico.default_params(2), dynamics, rollouts, mesh=mesh)
    problem = pmp.Problem(x0=jnp.zeros(2), final_state=jnp.array([1.0, 0.0]), limits=None)
    return Setup("via-point", ev, problem, np.full(cfg.n_search, 0.5, np.float32), rollouts, popsize)


def balance_4link(plan_batching: str = "auto", mesh=None, dtype: str = "float32") -> Setup:
    """``mesh``: passed to :func:`mpjax.planning.pmp.make_evaluate` (the ``scaling`` benchmark);
    ``dtype``: the task's, the plans' and the search's (float64 needs ``jax.enable_x64``)."""
    from tasks import registry

    task = registry.make("balance-4link", dtype=dtype)
    chain = task.params.chain
    n = chain.n_links
    cfg = pmp.Config(n_state=2 * n, n_control=n, n_steps=task.config.horizon, dt=task.config.dt)
    bounds = pmp.balance_bounds(cfg, chain.joint_low, chain.joint_high, dtype=chain.joint_low.dtype)
    tau = np.asarray(chain.torque_limit, np.float64)
    limits = aico.make_limits(
        2 * n,
        n,
        u_low=-tau,
        u_high=tau,
        u_weight=1e-2,
        x_low=np.concatenate([np.asarray(chain.joint_low) + 0.05, np.full(n, -np.inf)]),
        x_high=np.concatenate([np.asarray(chain.joint_high) - 0.05, np.full(n, np.inf)]),
        x_weight=1e4,
    )
    dynamics = lambda x, u: task.advance(task.derivative, x, u)  # noqa: E731
    ev = pmp.make_evaluate(
        task,
        cfg,
        bounds,
        aico.Config(max_iterations=50),
        aico.default_params(2 * n, damping=0.5, tolerance=1e-3),
        dynamics,
        1,
        plan_batching=plan_batching,
        mesh=mesh,
    )
    problem = pmp.Problem(x0=task.reset(jax.random.PRNGKey(0)).x, final_state=jnp.zeros(2 * n), limits=limits)
    theta0 = pmp.make_theta(
        cfg, 0.5, [[0.0, 0.2, -0.3, 0.0]], [[2.0] * n + [0.0] * n] * 2, [[-5.0] * n] * 2, chain.joint_low.dtype
    )
    mean = np.asarray(pmp.to_normalized(cfg, bounds, theta0), dtype)
    name = "balance-4link" if dtype == "float32" else f"balance-4link {dtype}"
    return Setup(name, ev, problem, mean, 1, 14, plan_batching)


def _search(setup: Setup):
    n = setup.mean.shape[0]
    config = cmaes.Config(n=n, popsize=setup.popsize)
    params = cmaes.default_params(config, sigma0=SIGMA0)
    return base.METHODS.get("cmaes"), config, params, base.make_bounds(0.0, 1.0, n=n)


def _generation_fn(setup: Setup):
    method, config, params, box = _search(setup)

    def objective(key, z):
        return setup.evaluate(key, z, setup.problem)[0]

    def generation(carry, key):
        return base.generation(key, method, objective, config, params, carry, bounds=box)

    return generation


def _carries(setup: Setup, trials: int | None):
    method, config, params, _ = _search(setup)
    mean = jnp.asarray(setup.mean)
    if trials is None:
        return base.start(jax.random.PRNGKey(0), method, mean, config, params)
    keys = jax.random.split(jax.random.PRNGKey(0), trials)
    return jax.vmap(lambda k: base.start(k, method, mean, config, params))(keys)


def _plan_stats(setup: Setup, carry, key) -> dict:
    """AICO iterations and rejected iterations of the first generation's samples (as ours evaluates them)."""
    method, config, params, box = _search(setup)

    def plans(carry, key):
        ask_key, eval_key = jax.random.split(key)  # as base.generation splits
        samples, _ = method.ask(ask_key, carry.state, config, params)
        evaluated, _, _ = base.repair(box, samples)
        plan = setup.evaluate(eval_key, evaluated, setup.problem)[1]
        return plan.iterations, plan.nonfinite

    iterations, nonfinite = jax.jit(plans)(carry, key)
    return dict(
        aico_iterations_mean=float(np.mean(iterations)),
        aico_iterations_max=int(np.max(iterations)),
        nonfinite_plans=int(np.sum(nonfinite)),
    )


def _peer(setup: Setup, popsize: int, repeats: int, per_sample: bool = False):
    """pycma ask → one jitted single-sample plan + rollouts call per sample → tell; seconds per generation.

    With ``per_sample`` (the 4-link problem on a GPU, where one sample's plan takes seconds and a
    generation of λ samples minutes) the median of ``repeats`` single-sample calls is timed and the
    generation time is λ × that (pycma's own ask/tell costs microseconds beside it).
    """
    try:
        import cma
    except ImportError:
        return None
    base_key = jax.random.PRNGKey(1)

    def one(index, z):
        costs, plans, _ = setup.evaluate(jax.random.fold_in(base_key, index), z[None], setup.problem)
        return jnp.stack([costs[0], plans.iterations[0].astype(costs.dtype)])  # one read-back per sample

    z0 = np.asarray(setup.mean, np.float32)
    t0 = time.perf_counter()
    compiled = jax.jit(one).lower(np.int32(0), z0).compile()
    compile_s = time.perf_counter() - t0
    es = cma.CMAEvolutionStrategy(
        np.asarray(setup.mean, np.float64), SIGMA0, {"popsize": popsize, "bounds": [0, 1], "verbose": -9, "seed": 1}
    )
    counter = [0]
    iterations: list[int] = []

    def generation():
        X = es.ask()
        costs = []
        for x in X:
            cost, its = np.asarray(compiled(np.int32(counter[0]), np.asarray(x, np.float32)))
            counter[0] += 1
            costs.append(float(cost))
            iterations.append(int(its))
        finite = [c for c in costs if np.isfinite(c)]
        worst = max(finite) + 1.0 if finite else 0.0
        es.tell(X, [c if np.isfinite(c) else worst for c in costs])  # non-finite ranks worst, as base.sanitize

    name = f"pycma {cma.__version__} ask/tell + one jitted plan+rollouts call per sample"
    if per_sample:
        X = es.ask()

        def sample():
            _, its = np.asarray(compiled(np.int32(counter[0]), np.asarray(X[0], np.float32)))
            counter[0] += 1
            iterations.append(int(its))

        timing = time_python(sample, repeats=repeats)
        gen_s = popsize * timing.median_s
        name += f" (λ × the median single-sample call, {repeats} runs)"
    else:
        timing = time_python(generation, repeats=repeats)
        gen_s = timing.median_s
    return dict(
        name=name,
        gen_s=gen_s,
        runs_s=list(timing.times_s),
        compile_s=compile_s,
        aico_iterations_mean=float(np.mean(iterations)),
    )


def _resolved(batching: str) -> str:
    return ("map" if jax.default_backend() == "cpu" else "vmap") if batching == "auto" else batching


def _rows(
    setup: Setup, trial_counts: tuple[int, ...], repeats: int, peer_per_sample: bool = False, with_peer: bool = True
) -> list[dict]:
    _, config, _, _ = _search(setup)
    lam, D, n = config.popsize, config.n, setup.rollouts
    gen = _generation_fn(setup)
    key = jax.random.PRNGKey(2)
    batching = _resolved(setup.plan_batching)
    common = dict(problem=setup.name, D=D, popsize=lam, rollouts=n, plan_batching=batching)
    peer = _peer(setup, lam, repeats, per_sample=peer_per_sample) if with_peer else None
    peer_name = peer["name"] if peer else None
    peer_extra = (
        dict(
            peer_compile_s=peer["compile_s"],
            peer_runs_s=peer["runs_s"],
            peer_aico_iterations_mean=peer["aico_iterations_mean"],
        )
        if peer
        else {}
    )
    rows = []

    carry = _carries(setup, None)
    timing = time_jax(gen, carry, key, repeats=repeats)
    episodes = lam * n
    peer_s = peer["gen_s"] if peer else None
    rows.append(
        row(
            f"{setup.name} 1 trial λ={lam} n={n}, plans {batching}",
            timing,
            peer_name,
            peer_s,
            **common,
            trials=1,
            episodes=episodes,
            episodes_per_s=episodes / timing.median_s,
            peer_episodes_per_s=episodes / peer_s if peer_s else None,
            **_plan_stats(setup, carry, key),
            **peer_extra,
        )
    )
    for trials in trial_counts:
        carries = _carries(setup, trials)
        keys = jax.random.split(key, trials)
        timing = time_jax(jax.vmap(gen), carries, keys, repeats=repeats)
        episodes = trials * lam * n
        peer_s = trials * peer["gen_s"] if peer else None
        rows.append(
            row(
                f"{setup.name} {trials} trials (vmap) λ={lam} n={n}, plans {batching}",
                timing,
                (peer_name + ", one trial at a time, extrapolated") if peer else None,
                peer_s,
                **common,
                trials=trials,
                episodes=episodes,
                episodes_per_s=episodes / timing.median_s,
                peer_episodes_per_s=episodes / peer_s if peer_s else None,
                **peer_extra,
            )
        )
    return rows


def run(quick: bool, sizes: tuple[int, ...] | None = None) -> list[dict]:
    t0 = time.perf_counter()
    on_cpu = jax.devices()[0].platform == "cpu"
    rows = []
    with jax.default_matmul_precision("highest"):
        if quick:
            setup = via_point(rollouts=QUICK["rollouts"], popsize=QUICK["popsize"])
            rows += _rows(setup, tuple(sizes or (QUICK["trials"],)), MIN_REPEATS)
        else:
            rows += _rows(via_point(), tuple(sizes or (VIA_TRIALS,)), 7)
            # on a 2-core CPU one 4-link generation takes seconds: single trial, minimum repeats
            balance_trials = () if on_cpu else tuple(sizes or (BALANCE_TRIALS,))
            rows += _rows(balance_4link(), balance_trials, MIN_REPEATS, peer_per_sample=not on_cpu)
            # the other plan batching, single trial, for comparison (ours only)
            other = "vmap" if on_cpu else "map"
            if not on_cpu:
                other = None  # on a GPU a sequential map over λ plans is latency-bound: not timed
            if other:
                rows += _rows(balance_4link(other), (), MIN_REPEATS, with_peer=False)
            if not on_cpu:  # float64: AICO's parallel-in-time sweeps (pmp-balance4 learns so on a GPU)
                with jax.enable_x64(True):
                    rows += _rows(balance_4link(dtype="float64"), balance_trials, MIN_REPEATS, with_peer=False)
    for r in rows:
        r.setdefault("benchmark_wall_s", time.perf_counter() - t0)
    return rows


register(
    Benchmark(
        name="pmp-generation",
        description="One jitted CMA-ES generation of PMP learning (sample → AICO plan → noisy rollouts → "
        "update), single and vmapped trials, vs pycma with one jitted plan+rollouts call per sample.",
        run=run,
        notes=__doc__.split("\n\n", 1)[1].strip(),
    )
)
