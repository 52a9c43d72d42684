"""Benchmark ``dmp``: batched DMP rollouts and single-trajectory latency against NumPy/Cython and PyTorch peers.

B2a — throughput. N = 4096 trajectories × T = 1000 steps × D = 7 DoF × K = 10 basis
functions (Schaal form, α_z = 25, β_z = 6.25, α_x = −ln 0.01, Δt = 1 ms, τ = 1 s), random
weights, goals and starts per trajectory, shared τ; positions *and* velocities written, i.e.
N·(T+1)·D·2 float32 = 229 MB (the same outputs and sizes in every row). Rate = rollout
steps/s = N·T / time. mpjax rows, all through :func:`mpjax.primitives.dmp.rollout_batch`:

* ``solver=linear``: the closed form with ``layout="bdt"``, i.e. outputs y, ẏ of shape
  (N, D, T+1), time last: each is one GEMM Θ Y(τ) of the (N·D, K+4) parameter rows Θ against the
  (K+4, T+1) output basis, written in the GEMM's own order; the basis (:func:`~mpjax.primitives.dmp.linear_basis`)
  is computed once in the call, τ being shared;
* ``solver=linear, basis once per τ``: the same with the basis computed once before the timed
  calls and passed in (``basis=``), as a learner whose τ stays fixed does;
* ``solver=linear, layout=btd``: outputs (N, T+1, D), the layout of :func:`~mpjax.primitives.dmp.rollout`
  (one elementwise fusion per output; this row was ``solver=linear`` before the GEMM path);
* ``solver=parallel`` (associative scan) and ``solver=scan`` (``lax.scan``), layout (N, T+1, D).

Peers, in the same process (their outputs are (T+1, D) per trajectory and (N, T+1, D)):

* ``movement_primitives`` DMP, its fastest stepper (``rk4-cython``), one trajectory at a time
  as the library works (``open_loop``, ``int_dt = Δt``), timed over a few trajectories and
  extrapolated per trajectory to N (its cost per trajectory is constant);
* ``mp_pytorch`` DMP (``MPFactory``, ``mp_type="dmp"``, its batched Euler loop over time), the
  whole batch at once: torch CPU with ``torch.set_num_threads(2)`` on a CPU run, CUDA on a
  GPU run. Its constants are mapped to ours (α = 25, β = α/4, ``alpha_phase`` = −ln 0.01,
  τ = 1); its basis (centres linear in time, its bandwidth rule) differs, which does not
  change the cost.

Memory roofline. Every B2a row reports ``achieved_gbs`` = (bytes read + bytes written) / time
(read: the parameters, and the basis where it is passed in) and its fraction of the device's
memory bandwidth, ``roofline_fraction_of_peak``: against the data sheet on a GPU (``peak_gbs``,
found from the device kind: H100 SXM 3350, H100 PCIe 2000, H100 NVL 3900, H200 4800 GB/s),
against a same-size device copy on a CPU (which has no such figure here). Two reference rows
time, in the same run, a same-size device copy (the two outputs' arrays read and written,
``x · 1.0001``: ``copy_gbs``; ``roofline_fraction_of_copy`` = a row's bandwidth / it) and a
same-size fill (written only: the bound of a computation that only writes its output). The
linear rows and the references are timed interleaved (A B C … A B C …), so that they see the
same machine, and carry ``xla_bytes_accessed``, XLA's own count of the bytes the compiled call
moves (``cost_analysis``): ≈ bytes read + written when the outputs are written in one pass,
more where XLA adds one (a transpose). On a small CPU VM the rows that write 229 MB are
dominated by the first-touch page faults of a fresh output, as the fill row shows.

B2b — latency. One trajectory of T = 1000 steps for the movement_primitives JOSS-paper
configurations D ∈ {3, 6, 15, 50} × K ∈ {10, 30, 60}: mpjax's jitted single rollout (the
``"linear"`` solver; the ``"scan"`` time as an extra column) vs ``rk4-cython`` ``open_loop``
(CPU runs only: its peer is a CPU library).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from mpjax.host.bench import Benchmark, register, row, time_interleaved, time_jax, time_python
from mpjax.primitives import dmp

THROUGHPUT = dict(n=4096, steps=1000, dims=7, basis=10)
QUICK_THROUGHPUT = dict(n=64, steps=100, dims=2, basis=10)
LATENCY_DIMS = (3, 6, 15, 50)
LATENCY_BASIS = (10, 30, 60)
QUICK_LATENCY = ((3, 10),)
DT = 1e-3
# data-sheet memory bandwidths (GB/s), the first whose words all occur in the device kind wins
PEAK_GBS = (("h100 pcie", 2000.0), ("h100 nvl", 3900.0), ("h100", 3350.0), ("h200", 4800.0))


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
        tau=jnp.asarray(config.n_steps * DT, jnp.float32),  # τ = T Δt: 1 s (quick: 0.1 s), as the peers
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


def _nbytes(tree) -> int:
    return sum(int(np.prod(np.shape(x))) * np.dtype(x.dtype).itemsize for x in jax.tree_util.tree_leaves(tree))


def _xla_bytes(fn: Callable[..., Any], args: tuple) -> float | None:
    """XLA's own count of the bytes a compiled call reads and writes (``cost_analysis``), or None:
    close to ours when every array is touched once, larger where XLA adds a pass (a transpose)."""
    cost = jax.jit(fn).lower(*args).compile().cost_analysis()
    cost = cost[0] if isinstance(cost, list | tuple) and cost else cost
    return float(cost["bytes accessed"]) if isinstance(cost, dict) and "bytes accessed" in cost else None


def _peak_gbs(kind: str) -> float | None:
    """The data-sheet memory bandwidth of a GPU named ``kind`` (GB/s), or None if not known."""
    kind = kind.lower()
    for key, value in PEAK_GBS:
        if all(word in kind for word in key.split()):
            return value
    return None


def _throughput_rows(quick: bool, sizes) -> list[dict]:
    shape = dict(QUICK_THROUGHPUT if quick else THROUGHPUT)
    dev = jax.devices()[0]
    platform = dev.platform
    rows = []
    for n in sizes or (shape["n"],):
        steps, dims, basis = shape["steps"], shape["dims"], shape["basis"]
        weights, y0, goal = _problem(n, dims, basis)
        out_shape = (n, dims, steps + 1)  # layout="bdt"; the scan and parallel rows: (n, steps + 1, dims)
        nbytes = 2 * int(np.prod(out_shape)) * 4  # y and yd, float32
        peers = []
        mp_s, mp_name = _movement_primitives(dims, basis, steps, weights[:4], y0[:4], goal[:4])
        if mp_s is not None:
            peers.append((mp_name, mp_s * n))
        torch_s, torch_name = _mp_pytorch(dims, basis, steps, weights, y0, goal, "cuda" if platform == "gpu" else "cpu")
        if torch_s is not None:
            peers.append((torch_name, torch_s))
        case = f"B2a N={n} T={steps} D={dims} K={basis}"

        linear = _config(dims, basis, steps, "linear")
        params = _batched_params(linear, weights, y0, goal)
        lin_basis = jax.block_until_ready(jax.jit(dmp.linear_basis, static_argnums=0)(linear, params.tau))  # once per τ
        outputs = (jnp.ones(out_shape, jnp.float32), jnp.ones(out_shape, jnp.float32))
        # (row name, fn, args, bytes read, extra fields); timed interleaved (A B C ... A B C ...)
        # so that the rows and the copy they are compared with see the same machine
        cases: list[tuple[str, Callable[..., Any], tuple, int, dict[str, Any]]] = [
            (
                f"{case}, solver=linear",
                lambda p: dmp.rollout_batch(linear, p, layout="bdt"),
                (params,),
                _nbytes(params),
                dict(solver="linear", layout="bdt", basis_from="in the call"),
            ),
            (
                f"{case}, solver=linear, basis once per τ",
                lambda p, b: dmp.rollout_batch(linear, p, layout="bdt", basis=b),
                (params, lin_basis),
                _nbytes((params, lin_basis)),
                dict(solver="linear", layout="bdt", basis_from="precomputed"),
            ),
            (
                f"{case}, solver=linear, layout=btd",
                lambda p: dmp.rollout_batch(linear, p),
                (params,),
                _nbytes(params),
                dict(solver="linear", layout="btd", basis_from="in the call"),
            ),
            (
                f"{case}, same-size device copy",
                lambda xs: tuple(x * 1.0001 for x in xs),  # not a bare copy, which XLA may elide
                (outputs,),
                nbytes,
                dict(solver=None),
            ),
            (
                f"{case}, same-size device fill (write only)",
                lambda v: tuple(jnp.broadcast_to(v, out_shape) for _ in range(2)),
                (jnp.float32(1.0),),
                4,
                dict(solver=None),
            ),
        ]
        # 11 runs: on a small VM a fresh 229 MB output is dominated by first-touch page faults,
        # whose cost varies from call to call
        timings = time_interleaved([(fn, args) for _, fn, args, _, _ in cases], repeats=11)
        timed = [
            (name, timing, read, extra | dict(xla_bytes_accessed=_xla_bytes(fn, args)))
            for (name, fn, args, read, extra), timing in zip(cases, timings, strict=True)
        ]
        del cases, outputs  # 229 MB, before the parallel solver's intermediates
        copy_s = next(t.median_s for name, t, _, _ in timed if name.endswith("device copy"))
        copy_gbs = 2 * nbytes / copy_s / 1e9  # read + written
        sheet = _peak_gbs(dev.device_kind) if platform == "gpu" else None
        peak_gbs = sheet or copy_gbs
        peak_from = "data sheet" if sheet else "same-size device copy in this run"

        def bandwidth(read: int, seconds: float) -> dict[str, Any]:
            achieved = (read + nbytes) / seconds / 1e9
            return dict(
                bytes_read=read,
                bytes_written=nbytes,
                achieved_gbs=achieved,
                written_gbs=nbytes / seconds / 1e9,
                roofline_fraction_of_peak=achieved / peak_gbs,
                roofline_fraction_of_copy=achieved / copy_gbs,
                copy_gbs=copy_gbs,
                peak_gbs=peak_gbs,
                peak_from=peak_from,
            )

        for solver in ("parallel", "scan"):
            config = _config(dims, basis, steps, solver)
            p = _batched_params(config, weights, y0, goal)
            timing = time_jax(lambda p, config=config: dmp.rollout_batch(config, p), p, repeats=11)
            timed.append((f"{case}, solver={solver}", timing, _nbytes(p), dict(solver=solver, layout="btd")))
        for name, timing, read, extra in timed:
            common = dict(
                trajectories=n, steps=steps, dims=dims, basis=basis, **extra, **bandwidth(read, timing.median_s)
            )
            if extra["solver"] is None:  # the reference rows: no rollout, no peer
                rows.append(row(name, timing, **common))
                continue
            common["steps_per_s"] = n * steps / timing.median_s
            for peer, peer_s in peers or [(None, None)]:
                rows.append(
                    row(name, timing, peer, peer_s, peer_steps_per_s=n * steps / peer_s if peer_s else None, **common)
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
