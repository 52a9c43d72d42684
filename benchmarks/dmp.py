"""Benchmark ``dmp``: batched DMP rollouts and single-trajectory latency against NumPy/Cython and PyTorch peers.

B2a — throughput. N = 4096 trajectories × T = 1000 steps × D = 7 DoF × K = 10 basis
functions (Schaal form, α_z = 25, β_z = 6.25, α_x = −ln 0.01, Δt = 1 ms, τ = 1 s), random
weights, goals and starts per trajectory, shared τ; positions *and* velocities written, i.e.
N·(T+1)·D·2 float32 = 229 MB. Rate = rollout steps/s = N·T / time. mpjax rows:
``solver="linear"`` (the closed form B(τ)θ; the response basis is computed once per call
because τ is shared), ``"parallel"`` (associative scan) and ``"scan"`` (``lax.scan``), all
through :func:`mpjax.primitives.dmp.rollout_batch`. Peers, in the same process:

* ``movement_primitives`` DMP, its fastest stepper (``rk4-cython``), one trajectory at a time
  as the library works (``open_loop``, ``int_dt = Δt``), timed over a few trajectories and
  extrapolated per trajectory to N (its cost per trajectory is constant);
* ``mp_pytorch`` DMP (``MPFactory``, ``mp_type="dmp"``, its batched Euler loop over time), the
  whole batch at once: torch CPU with ``torch.set_num_threads(2)`` on a CPU run, CUDA on a
  GPU run. Its constants are mapped to ours (α = 25, β = α/4, ``alpha_phase`` = −ln 0.01,
  τ = 1); its basis (centres linear in time, its bandwidth rule) differs, which does not
  change the cost.

On a GPU the row also reports the fraction of the memory roofline: bytes written / time
against the card's peak bandwidth (``peak_gbs``: H100 SXM 3350, H200 4800 GB/s) and against
the bandwidth of a same-sized device copy measured in the same run (``copy_gbs``).

B2b — latency. One trajectory of T = 1000 steps for the movement_primitives JOSS-paper
configurations D ∈ {3, 6, 15, 50} × K ∈ {10, 30, 60}: mpjax's jitted single rollout (the
``"linear"`` solver; the ``"scan"`` time as an extra column) vs ``rk4-cython`` ``open_loop``
(CPU runs only: its peer is a CPU library).
"""

from __future__ import annotations

import math
import time

import jax
import jax.numpy as jnp
import numpy as np

from mpjax.host.bench import Benchmark, register, row, time_jax, time_python
from mpjax.primitives import dmp

THROUGHPUT = dict(n=4096, steps=1000, dims=7, basis=10)
QUICK_THROUGHPUT = dict(n=64, steps=100, dims=2, basis=10)
LATENCY_DIMS = (3, 6, 15, 50)
LATENCY_BASIS = (10, 30, 60)
QUICK_LATENCY = ((3, 10),)
DT = 1e-3
PEAK_GBS = {"h100": 3350.0, "h200": 4800.0}  # HBM3 SXM data-sheet bandwidths


def _config(dims: int, basis: int, steps: int, solver: str) -> dmp.Config:
    return dmp.Config(
        n_dims=dims, n_basis=basis, formulation="schaal", dt=DT, n_steps=steps, solver=solver, overlap=0.8
    )


def _problem(n: int, dims: int, basis: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    return (
        (rng.normal(size=(n, dims, basis)) * 100).astype(np.float32),
        rng.normal(size=(n, dims)).astype(np.float32),
        rng.normal(size=(n, dims)).astype(np.float32),
    )


def _batched_params(config, weights, y0, goal) -> dmp.Params:
    n = weights.shape[0]
    return dmp.Params(
        weights=jnp.asarray(weights),
        y0=jnp.asarray(y0),
        goal=jnp.asarray(goal),
        tau=jnp.asarray(1.0, jnp.float32),
        amplitude=jnp.ones((config.n_dims,), jnp.float32),
        yd0=jnp.zeros((n, config.n_dims), jnp.float32),
    )


def _movement_primitives(dims: int, basis: int, steps: int, weights, y0, goal):
    """Seconds per trajectory of movement_primitives' fastest stepper, or None if missing."""
    try:
        from movement_primitives.dmp import DMP
        from movement_primitives.dmp._dmp import DMP_STEP_FUNCTIONS
    except ImportError:
        return None, None
    stepper = "rk4-cython" if "rk4-cython" in DMP_STEP_FUNCTIONS else "rk4"
    peers = []
    for i in range(len(weights)):
        m = DMP(n_dims=dims, execution_time=steps * DT, dt=DT, n_weights_per_dim=basis, int_dt=DT)
        m.configure(start_y=y0[i].astype(np.float64), goal_y=goal[i].astype(np.float64))
        m.set_weights(weights[i].astype(np.float64).ravel())
        peers.append(m)

    def run_all():
        for m in peers:
            m.open_loop(step_function=stepper)

    timing = time_python(run_all)
    return timing.median_s / len(peers), f"movement_primitives DMP ({stepper}, one trajectory at a time)"


def _mp_pytorch(dims: int, basis: int, steps: int, weights, y0, goal, device: str):
    """Seconds for mp_pytorch's DMP on the whole batch, or None if missing."""
    try:
        import torch
        from mp_pytorch.mp import MPFactory
    except ImportError:
        return None, None
    if device == "cuda" and not torch.cuda.is_available():
        return None, None
    if device == "cpu":
        torch.set_num_threads(2)
    n = len(weights)
    mp = MPFactory.init_mp(
        mp_type="dmp",
        mp_args=dict(
            num_basis=basis,
            basis_bandwidth_factor=2,
            num_basis_outside=0,
            alpha=25.0,
            alpha_phase=-math.log(0.01),
            dt=DT,
            weights_scale=1.0,
            goal_scale=1.0,
        ),
        num_dof=dims,
        tau=steps * DT,
        dtype=torch.float32,
        device=device,
    )
    params = torch.as_tensor(np.concatenate([weights, goal[:, :, None]], axis=2).reshape(n, -1), device=device)
    times = torch.linspace(0.0, steps * DT, steps + 1, device=device).expand(n, steps + 1).contiguous()
    init_time = torch.zeros(n, device=device)
    init_pos = torch.as_tensor(y0, device=device)
    init_vel = torch.zeros(n, dims, device=device)

    def run_once():
        mp.reset()
        mp.update_inputs(times=times, params=params, init_time=init_time, init_pos=init_pos, init_vel=init_vel)
        out = mp.get_trajs(get_pos=True, get_vel=True)
        if device == "cuda":
            torch.cuda.synchronize()
        return out

    with torch.no_grad():
        timing = time_python(run_once)
    threads = f"{torch.get_num_threads()} threads" if device == "cpu" else "CUDA"
    return timing.median_s, f"mp_pytorch DMP (torch {torch.__version__}, {threads}, whole batch)"


def _copy_bandwidth(nbytes: int) -> float:
    """GB/s of a device copy of nbytes (read + write counted)."""
    x = jnp.ones((nbytes // 4,), jnp.float32)
    timing = time_jax(lambda a: a * 1.0001, x)
    return 2 * nbytes / timing.median_s / 1e9


def _peak_gbs(kind: str) -> float | None:
    kind = kind.lower()
    for key, value in PEAK_GBS.items():
        if key in kind:
            return value
    return None


def _throughput_rows(quick: bool, sizes) -> list[dict]:
    shape = dict(QUICK_THROUGHPUT if quick else THROUGHPUT)
    platform = jax.devices()[0].platform
    rows = []
    for n in sizes or (shape["n"],):
        steps, dims, basis = shape["steps"], shape["dims"], shape["basis"]
        weights, y0, goal = _problem(n, dims, basis)
        nbytes = n * (steps + 1) * dims * 2 * 4
        peers = []
        mp_s, mp_name = _movement_primitives(dims, basis, steps, weights[:4], y0[:4], goal[:4])
        if mp_s is not None:
            peers.append((mp_name, mp_s * n))
        torch_s, torch_name = _mp_pytorch(dims, basis, steps, weights, y0, goal, "cuda" if platform == "gpu" else "cpu")
        if torch_s is not None:
            peers.append((torch_name, torch_s))
        extra_gpu = {}
        if platform == "gpu":
            extra_gpu = dict(copy_gbs=_copy_bandwidth(nbytes), peak_gbs=_peak_gbs(jax.devices()[0].device_kind))
        for solver in ("linear", "parallel", "scan"):
            config = _config(dims, basis, steps, solver)
            params = _batched_params(config, weights, y0, goal)
            # 11 runs: on a small VM a fresh 229 MB output is dominated by first-touch page
            # faults, whose cost varies from call to call
            timing = time_jax(lambda p, config=config: dmp.rollout_batch(config, p), params, repeats=11)
            written_gbs = nbytes / timing.median_s / 1e9
            common = dict(
                solver=solver,
                trajectories=n,
                steps=steps,
                dims=dims,
                basis=basis,
                bytes_written=nbytes,
                steps_per_s=n * steps / timing.median_s,
                written_gbs=written_gbs,
            )
            if extra_gpu:
                common.update(extra_gpu)
                common["roofline_fraction_of_copy"] = written_gbs / extra_gpu["copy_gbs"]
                if extra_gpu["peak_gbs"]:
                    common["roofline_fraction_of_peak"] = written_gbs / extra_gpu["peak_gbs"]
            case = f"B2a N={n} T={steps} D={dims} K={basis}, solver={solver}"
            for name, peer_s in peers or [(None, None)]:
                rows.append(
                    row(case, timing, name, peer_s, peer_steps_per_s=n * steps / peer_s if peer_s else None, **common)
                )
    return rows


def _latency_rows(quick: bool) -> list[dict]:
    steps = 100 if quick else 1000
    cases = QUICK_LATENCY if quick else [(d, k) for d in LATENCY_DIMS for k in LATENCY_BASIS]
    rows = []
    for dims, basis in cases:
        weights, y0, goal = _problem(1, dims, basis, seed=dims * 100 + basis)
        timings = {}
        for solver in ("linear", "scan"):
            config = _config(dims, basis, steps, solver)
            params = dmp.make_params(config, weights[0], y0[0], goal[0], tau=steps * DT)
            timings[solver] = time_jax(lambda p, config=config: dmp.rollout(config, p), params, repeats=15)
        peer_s, peer = _movement_primitives(dims, basis, steps, weights, y0, goal)
        rows.append(
            row(
                f"B2b one trajectory T={steps} D={dims} K={basis}",
                timings["linear"],
                peer,
                peer_s,
                solver="linear",
                scan_s=timings["scan"].median_s,
                scan_compile_s=timings["scan"].compile_s,
                dims=dims,
                basis=basis,
                steps=steps,
            )
        )
    return rows


def run(quick: bool, sizes: tuple[int, ...] | None = None) -> list[dict]:
    t0 = time.perf_counter()
    rows = _throughput_rows(quick, sizes)
    if jax.devices()[0].platform == "cpu" or quick:  # B2b's peer and targets are CPU ones
        rows += _latency_rows(quick)
    for r in rows:
        r.setdefault("benchmark_wall_s", time.perf_counter() - t0)
    return rows


register(
    Benchmark(
        name="dmp",
        description="DMP rollouts: batched throughput (B2a) and single-trajectory latency (B2b) vs "
        "movement_primitives (rk4-cython) and mp_pytorch.",
        run=run,
        notes=__doc__.split("\n\n", 1)[1].strip(),
    )
)
