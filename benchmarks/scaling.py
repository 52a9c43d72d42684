"""Benchmark ``scaling``: learner iterations on 1 device and sharded over all local devices (issue 23).

Each workload is one compiled call of a learner iteration, run in the same process twice: on one
device (``mesh=None``: the single-device program) and with its batch axis sharded over a 1-D
mesh of all P local devices (:mod:`mpjax.sharding`; XLA's SPMD partitioner splits the program).
Per row: ``devices`` (1 or P), ``ours_s`` (median of ≥ 5 runs, compile time apart in
``compile_s``, each run ended by ``block_until_ready``; the 1-device and the P-device runs
interleaved, :func:`mpjax.host.bench.time_interleaved`), ``scaling`` = t₁ / t_P (the P-device
row's ``peer`` is the same workload on one device, so ``ratio`` = ``scaling``),
``efficiency`` = scaling / P, ``units_per_s`` (episodes, plans or attempts per second) and
the agreement of the two results (``max_abs_diff``, ``max_rel_diff`` over the floating-point
outputs, ``int_mismatches`` over the integer and boolean ones; module docstring of
:mod:`mpjax.sharding`, Equality: equal to rounding, not bit for bit).

Workloads (the batch axis sharded in brackets):

* ``rollout``: a ``balance-4link`` rollout of B random-action episodes (T = 500, summary record,
  the early exit; [episodes]) — :func:`mpjax.rollout.rollout_batch` with ``mesh``; the episode
  keys are drawn inside the call. B = 10⁵ on a CPU, 10⁷ on a GPU (the issue's size); ``--sizes``
  replaces B.
* ``pmp-generation``: one CMA-ES generation of PMP learning (sample → AICO plan → noisy rollouts
  → update), as the ``pmp-generation`` benchmark builds it (:mod:`benchmarks.pmp_generation`).
  *1 trial* [the λ samples: plans and λ·n rollouts], :func:`mpjax.planning.pmp.make_evaluate` with
  ``mesh``; *T trials* [trials], ``jit(vmap(generation))`` over T independent carries,
  :func:`mpjax.sharding.vmap_sharded`. via-point (λ = 10, n = 20) 1 trial and T = 16 on a CPU,
  T = 1024 on a GPU; on a GPU also the 4-link (λ = 14, n = 1) at T = 80 trials. On one H100 a
  generation of 20 4-link trials took 6.1 s against 4.98 s for one (``pmp-generation``), and 15
  via-point trials as long as one: at the thesis' trial counts a GPU is latency-bound (AICO's
  sequential sweeps), and halving the trials per GPU cannot halve the time; the larger T are
  there for work that fills a GPU (the 1-trial via-point row shows the latency-bound case).
* ``vip``: one VIP estimate-and-execute step (:func:`mpjax.search.vip.step` with ``mesh``) on the
  thesis' 2-link balancer (``balance-2link``, velocity templates run by the SMDP executor,
  d_w = 21, pushes F ~ U[0, 25] N·s): the update over a full synthetic history of N = max(1000,
  B) (:func:`benchmarks.vip.synthetic_history`, VIP-diag; replicated on every device; the history
  must hold the B new triples), then B samples of π executed [samples]. B = 16384 on a GPU (where
  an update takes ~0.04 s, ``vip``'s GPU rows, and the B episodes dominate). On the CPU B = 256
  with the M-projection (no I-projection descent): with the I-projection the sharded program on
  4 forced host devices stalled (0 % CPU, XLA:CPU's execution threads blocked) in two of four
  runs at B = 64, N = 128, and its estimate differed from the one-device one (KL 0.0528 vs
  0.0557: the replicated update is another compiled program, and 10 × 10 grid line-search steps
  amplify its rounding), hence different samples and, the balancer's costs being discontinuous
  in the fall time, costs that differ by up to 10³.
* ``grasp``: one grasp-learning trial batch — R learning runs side by side, each CGB ``ask``
  (the merit's gradient ascents from every tried grasp, 6-D pose, capacity 47 = the box's 7
  demonstrations + 40 trials, 27 filled), the attempt, ``tell`` (:mod:`mpjax.grasping.cgb`) [runs],
  :func:`mpjax.sharding.vmap_sharded`. The attempt's reward is a smooth surrogate, exp(−½‖(a −
  a*_r)/ℓ‖²) with ℓ = 1 cm / 10° (the reward's own length scale, :mod:`tasks.grasp_task`) about a
  per-run target a*_r: the learner's work, not MJX's (an MJX attempt is a rollout of the one
  engine, sharded as the ``rollout`` rows are). R = 4096 on a GPU; on the CPU the test's trial
  (R = 3, capacity 12, 6 filled, ≤ 20 ascent steps): at R = 16 (4 runs per device) XLA:CPU's
  in-process all-reduce in the ascents' ``while_loop`` predicate stalled on 4 forced host devices
  of the 2-core machine ("expected 4 threads to join the rendezvous, but only 2 of them arrived",
  then XLA aborts after 40 s), where one run per device completes. The ascents
  (Newton steps, up to 200 per start) amplify rounding: at these sizes the chosen grasps agree to
  ~10⁻³ of the box, and where two maxima's merits nearly tie the other one may win (measured, 8
  runs: 7 within 6·10⁻³, one 0.13 apart); the tolerance of :data:`TOLERANCE` holds for the
  test's short ascents (20 steps).

**Forced host devices** (``XLA_FLAGS=--xla_force_host_platform_device_count=4`` on the CPU) split
one CPU into P XLA devices that share its cores: on the 2-core CI machine they cannot show a real
speed-up (``scaling`` ≈ 1 or below: the same work on the same cores, plus the partitioner's
collectives and the lock-step of sharded ``while_loop`` predicates); the rows check that the
sharded programs run, agree, and what they cost. The multi-GPU figures come from
``bash scripts/gpu_bench.sh scaling:NNN`` on an ``nvidia-h100-x2`` (the script's usage comment);
the issue's target there is ≥ 1.8× on 2 GPUs (≥ 3.5× on 4) for the rollout and the PMP generation.

``--quick``: tiny sizes of every workload (the test driver's, ``tests/sharding_driver.py``).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from mpjax import policies, sharding
from mpjax import rollout as ro
from mpjax.host.bench import MIN_REPEATS, Benchmark, register, row, time_interleaved

PUSH_RANGE = (0.0, 25.0)  # N·s, the thesis' 2-link pushes (Ch. 10)
VIP_CAPACITY = 1000  # the thesis' N (benchmarks/vip.py)
GRASP_DEMOS, GRASP_TRIALS, GRASP_FILLED = 7, 40, 27  # the box: demonstrations, trials; slots filled
GRASP_LENGTH = (0.01, np.deg2rad(10.0))  # m, rad: the surrogate reward's length scales


@dataclasses.dataclass(frozen=True)
class Case:
    """One workload at one size: ``jax.jit(fn)(*args)`` is the call; ``units`` counted per call."""

    name: str
    fn: Callable[..., Any]
    args: tuple
    units: int
    unit: str
    view: Callable[[Any], Any] = lambda out: out  # what of the result is compared (see pmp_case)


# ---------------------------------------------------------------------------------------------
# the workloads: (size, mesh) -> Case; mesh None is the one-device program


def rollout_case(episodes: int, mesh: Any, horizon: int | None = None) -> Case:
    """``balance-4link``, B = ``episodes`` random-action episodes, the episode axis over ``mesh``."""
    from tasks import registry

    task = registry.make("balance-4link")
    params = policies.uniform_params(task)

    def fn(key):
        keys = ro.episode_keys(key, episodes)
        traj = ro.rollout_batch(
            keys, task, policies.uniform_random, params, horizon=horizon, record="summary", mesh=mesh
        )
        return {"return": traj.episode_return, "length": traj.length, "terminated": traj.terminated}

    return Case(f"rollout balance-4link B={episodes}", fn, (jax.random.PRNGKey(0),), episodes, "episodes")


def pmp_case(problem: str, mesh: Any, trials: int | None = None, popsize=None, rollouts=None) -> Case:
    """One PMP generation of ``problem`` (``"via-point"`` or ``"balance-4link"``): a single trial
    with its λ samples over ``mesh`` (``trials`` None), or ``trials`` vmapped trials over it."""
    from benchmarks import pmp_generation as pg

    inner = mesh if trials is None else None  # one axis is sharded: the samples or the trials
    if problem == "via-point":
        setup = pg.via_point(rollouts=rollouts or 20, popsize=popsize, mesh=inner)
    elif problem == "balance-4link":
        setup = pg.balance_4link(mesh=inner)
    else:
        raise ValueError(f"problem={problem!r} is not known; allowed: via-point, balance-4link")
    generation = pg._generation_fn(setup)
    _, config, _, _ = pg._search(setup)
    lam, n = config.popsize, setup.rollouts
    key = jax.random.PRNGKey(2)
    if trials is None:
        return Case(
            f"pmp-generation {problem} 1 trial λ={lam} n={n}",
            generation,
            (pg._carries(setup, None), key),
            lam * n,
            "episodes",
            _without_eigenvectors,
        )
    batched = sharding.vmap_sharded(generation, mesh)
    keys = jax.random.split(key, trials)
    return Case(
        f"pmp-generation {problem} {trials} trials λ={lam} n={n}",
        lambda carries, keys: batched(carries, keys),
        (pg._carries(setup, trials), keys),
        trials * lam * n,
        "episodes",
        _without_eigenvectors,
    )


def _without_eigenvectors(out):
    """A generation's (carry, metrics) without CMA-ES's eigenvectors B: where eigenvalues of C
    (nearly) coincide, a rounding difference in C rotates B within their eigenspace (both are
    eigendecompositions of the same C; C, D and the mean are compared)."""
    carry, metrics = out
    return dataclasses.replace(carry, state=dataclasses.replace(carry.state, B=None)), metrics


def vip_case(
    samples: int, mesh: Any, capacity: int | None = None, problem: str = "balance-2link", projection: str = "I"
) -> Case:
    """One :func:`mpjax.search.vip.step` executing ``samples`` samples over ``mesh``: on the 2-link
    balancer (``"balance-2link"``) or, cheap for tests, the cannon (``"cannon"``); ``projection``
    ``"M"`` (no I-projection descent: a cheap compile) for tests."""
    from benchmarks import vip as vb
    from mpjax.search import vip

    if problem == "balance-2link":
        from tasks.experiments._vip_balance import balance_problem

        contextual = balance_problem(*PUSH_RANGE)
    elif problem == "cannon":
        from tasks.experiments._vip_baselines import cannon_problem

        contextual = cannon_problem()
    else:
        raise ValueError(f"problem={problem!r} is not known; allowed: balance-2link, cannon")
    d_s, d_w = contextual.situation_dim, contextual.param_dim
    capacity = max(VIP_CAPACITY, samples) if capacity is None else capacity
    config = vip.Config(
        situation_dim=d_s, param_dim=d_w, capacity=capacity, learn_variances=False, projection=projection
    )
    params = vb.problem_params(config)
    history = vb.synthetic_history(capacity, d_s=d_s, d_w=d_w)

    def fn(key, history):
        return vip.step(key, history, contextual.situation, contextual.costs, config, params, samples, mesh=mesh)

    return Case(f"vip {problem} N={capacity} B={samples}", fn, (jax.random.PRNGKey(3), history), samples, "episodes")


def grasp_case(
    runs: int,
    mesh: Any,
    capacity: int = GRASP_DEMOS + GRASP_TRIALS,
    filled: int = GRASP_FILLED,
    max_ascent_steps: int = 200,
) -> Case:
    """One CGB trial of ``runs`` grasp-learning runs (6-D poses of the box) over ``mesh``, the
    attempt's reward the surrogate of the module docstring."""
    from mpjax.grasping import cgb
    from tasks.experiments.grasp_learning import _box

    low, high = (np.asarray(b, np.float32) for b in _box("box"))
    scale = np.r_[np.full(3, GRASP_LENGTH[0]), np.full(3, GRASP_LENGTH[1])].astype(np.float32)
    config = cgb.Config(n_dims=6, capacity=capacity, max_ascent_steps=max_ascent_steps)
    params = cgb.default_params(config, low, high, lengthscale=scale, noise_var=0.01)
    rng = np.random.default_rng(0)
    targets = (low + (high - low) * rng.uniform(0.25, 0.75, (runs, 6))).astype(np.float32)
    tried = np.clip(targets[:, None] + 2 * scale * rng.standard_normal((runs, filled, 6)), low, high).astype(np.float32)

    def reward(action, target):
        return jnp.exp(-0.5 * jnp.sum(jnp.square((action - target) / scale), axis=-1))

    states = jax.vmap(lambda x, t: cgb.init(config, params, x, reward(x, t)))(jnp.asarray(tried), jnp.asarray(targets))

    def trial(state, key, target):
        action, info = cgb.ask(key, config, params, state)
        r = reward(action, target)
        return cgb.tell(config, params, state, action, r), {"action": action, "reward": r, "mean": info["mean"]}

    batched = sharding.vmap_sharded(trial, mesh)
    keys = jax.random.split(jax.random.PRNGKey(4), runs)
    return Case(
        f"grasp CGB trial R={runs} N={capacity}",
        lambda s, k, t: batched(s, k, t),
        (states, keys, jnp.asarray(targets)),
        runs,
        "attempts",
    )


# ---------------------------------------------------------------------------------------------
# comparing the two results


# the tolerance (rtol, atol) to which a sharded result equals the one-device one, per workload
# (np.allclose's |Δ| ≤ atol + rtol |a|; measured on 4 forced host devices, XLA:CPU, float32): a
# rollout's floats to rounding; a VIP step's (M-projection) 2-link costs ~10⁴ summed over 500 steps
# to 3·10⁻⁵ (B = 256); a PMP generation's through AICO's iterations and
# the CMA-ES update (costs ~10⁵); a CGB trial's chosen grasp to the ascent's stopping tolerance
# (10⁻⁴ whitened: a rounding difference moves where it stops, ~10⁻⁵ of the box)
TOLERANCE = {"rollout": (1e-5, 1e-5), "pmp-generation": (1e-4, 1e-4), "vip": (1e-4, 1e-5), "grasp": (1e-4, 1e-5)}


def compare(one: Any, many: Any, rtol: float = 0.0, atol: float = 0.0) -> dict:
    """Agreement of two results of the same structure: ``max_abs_diff``, ``max_rel_diff`` (|Δ| /
    max(|a|, 10⁻⁶) over the finite floats; a non-finite value must be non-finite in both, else it
    counts in ``int_mismatches``), ``int_mismatches`` (integer / boolean elements that differ) and
    ``max_tolerance_ratio`` = max |Δ| / (atol + rtol |a|) (≤ 1: within the tolerance; with both 0,
    0 where bit-equal and inf otherwise)."""
    max_abs = max_rel = ratio = 0.0
    mismatches = 0
    for a, b in zip(jax.tree.leaves(one), jax.tree.leaves(many), strict=True):
        a, b = np.asarray(a), np.asarray(b)
        if a.shape != b.shape:
            raise ValueError(f"results differ in shape: {a.shape} and {b.shape}")
        if np.issubdtype(a.dtype, np.inexact):
            fa, fb = np.isfinite(a), np.isfinite(b)
            mismatches += int(np.sum(fa != fb) + np.sum(~fa & ~fb & (a != b) & ~(np.isnan(a) & np.isnan(b))))
            both = fa & fb
            if both.any():
                d = np.abs(a[both].astype(np.float64) - b[both])
                max_abs = max(max_abs, float(d.max()))
                max_rel = max(max_rel, float((d / np.maximum(np.abs(a[both]), 1e-6)).max()))
                bound = atol + rtol * np.abs(a[both].astype(np.float64))
                with np.errstate(divide="ignore", invalid="ignore"):
                    ratio = max(ratio, float(np.nanmax(np.where(d > 0, d / bound, 0.0))))
        else:
            mismatches += int(np.sum(a != b))
    return {
        "max_abs_diff": max_abs,
        "max_rel_diff": max_rel,
        "int_mismatches": mismatches,
        "max_tolerance_ratio": ratio,
    }


def run_both(one: Case, many: Case, mesh) -> tuple[Any, Any]:
    """The results of the one-device case and of the sharded one (its inputs replicated on the mesh
    first: inside ``jit`` an input committed to one device cannot be constrained onto the mesh)."""
    out_one = jax.block_until_ready(jax.jit(one.fn)(*one.args))
    out_many = jax.block_until_ready(jax.jit(many.fn)(*sharding.place_replicated(many.args, mesh)))
    return out_one, out_many


def devices_used(out: Any) -> int:
    """The most devices any output leaf lives on (a sharded result: P)."""
    return max((len(x.sharding.device_set) for x in jax.tree.leaves(out) if hasattr(x, "sharding")), default=1)


# ---------------------------------------------------------------------------------------------
# sizes and the run


# tiny sizes of the four workloads (the test driver's and --quick): λ, B and R not multiples of 4,
# so that every padding path runs; cheap compiles (the cannon and the M-projection for VIP)
TINY: dict[str, Callable[[Any], Case]] = {
    "rollout": partial(rollout_case, 10, horizon=60),
    "pmp-generation": partial(pmp_case, "via-point", popsize=6, rollouts=2),
    "vip": partial(vip_case, 6, capacity=16, problem="cannon", projection="M"),
    "grasp": partial(grasp_case, 3, capacity=12, filled=6, max_ascent_steps=20),
}


def cases(quick: bool, sizes: tuple[int, ...] | None, on_cpu: bool) -> list[Callable[[Any], Case]]:
    """The builders (mesh -> Case) of a run (module docstring)."""
    if quick:
        return list(TINY.values())
    episodes = sizes or ((100_000,) if on_cpu else (10_000_000,))
    out: list[Callable[[Any], Case]] = [partial(rollout_case, b) for b in episodes]
    out += [partial(pmp_case, "via-point"), partial(pmp_case, "via-point", trials=16 if on_cpu else 1024)]
    if not on_cpu:  # one 4-link generation takes seconds on a 2-core CPU (benchmarks/pmp_generation.py)
        out += [partial(pmp_case, "balance-4link", trials=80)]
    if on_cpu:  # module docstring: the M-projection, and the test's grasp trial, on the 2-core CPU
        out += [partial(vip_case, 256, projection="M"), TINY["grasp"]]
    else:
        out += [partial(vip_case, 16384), partial(grasp_case, 4096)]
    return out


def _rows(build: Callable[[Any], Case], mesh, repeats: int) -> list[dict]:
    one, many = build(None), build(mesh)
    many_args = sharding.place_replicated(many.args, mesh)  # on the mesh before the call (module docstring)
    t_one, t_many = time_interleaved([(one.fn, one.args), (many.fn, many_args)], repeats=repeats)
    out_one, out_many = run_both(one, many, mesh)
    workload = one.name.split()[0]
    rtol, atol = TOLERANCE[workload]
    agreement = compare(one.view(out_one), one.view(out_many), rtol, atol) | {"rtol": rtol, "atol": atol}
    p = mesh.devices.size
    common = dict(workload=workload, unit=one.unit, units=one.units)
    speed = t_one.median_s / t_many.median_s
    return [
        row(
            f"{one.name}, 1 device",
            t_one,
            **common,
            devices=1,
            scaling=1.0,
            efficiency=1.0,
            units_per_s=one.units / t_one.median_s,
            episodes_per_s=one.units / t_one.median_s,
        ),
        row(
            f"{one.name}, {p} devices",
            t_many,
            "the same workload on 1 device (this run)",
            t_one.median_s,
            **common,
            devices=p,
            devices_used=devices_used(out_many),
            scaling=speed,
            efficiency=speed / p,
            units_per_s=one.units / t_many.median_s,
            episodes_per_s=one.units / t_many.median_s,
            **agreement,
        ),
    ]


def run(quick: bool, sizes: tuple[int, ...] | None = None) -> list[dict]:
    mesh = sharding.default_mesh()
    if mesh is None:
        raise ValueError(
            "scaling needs several local devices; got 1 (on a CPU set "
            "XLA_FLAGS=--xla_force_host_platform_device_count=4 before jax starts)"
        )
    on_cpu = jax.devices()[0].platform == "cpu"
    t0 = time.perf_counter()
    rows = []
    with jax.default_matmul_precision("highest"):
        for build in cases(quick, sizes, on_cpu):
            rows += _rows(build, mesh, MIN_REPEATS)
    for r in rows:
        r.setdefault("benchmark_wall_s", time.perf_counter() - t0)
    return rows


register(
    Benchmark(
        name="scaling",
        description="Learner iterations (balance-4link rollout, PMP generation, VIP step, CGB grasp trial) on 1 "
        "device and sharded over all local devices: per row the device count and the scaling factor vs 1 device.",
        run=run,
        notes=__doc__.split("\n\n", 1)[1].strip(),
    )
)
