"""Benchmark ``lawer``: LAWER's FQI iteration and full pendulum learning run, against CE-Tree (thesis Ch. 4).

Rows:

* ``fqi-iteration N=…`` — one LAWER FQI iteration (Algorithm 1: targets, the LWR Q at the data,
  local advantage statistics, the advantage-weighted V fit at {s_i} ∪ {s'_i}, Eqs. 4.13–4.16)
  at N samples, given the per-data-set cache (:func:`mpjax.value.lawer.prepare`, timed apart:
  ``prepare_s``). Data: N pendulum transitions with states uniform in [−π, π) × [−8, 8],
  torques uniform in [−5, 5], D = diag(30, 3), D_A = diag(2), λ = 1e-3, τ = 4, float32. Kernel
  storage ``"auto"``: dense for N ≤ 16384 (3 N² floats: 2.7 GB at N = 15000), chunked above
  (N = 50000: no N² array; fits a 24 GB host and an 80 GB GPU); and (not in ``quick``)
  ``"neighbours"``, the K = 256 truncated kernels the reproduction uses. Median of ≥ 5 runs; compile
  time apart. Peer: one CE-Tree FQI iteration at the same N (scikit-learn ExtraTrees fit, 20
  trees, K = 3, n_min = 2, then the CE max at the N successors: 3 × 10 ensemble predictions
  per sample), median of 5 runs (once per N; tens of seconds a run at N ≥ 15000).
* ``full-run pendulum`` — a whole LAWER learning run on the pendulum (c₂ = 0.005; the
  ``lawer`` reproduction's setting: 6 cycles of 5 + 5 episodes × 150 steps, L = 150, K = 256
  truncated kernels, one trial), wall time. Timed twice: the first run includes compilation, ``compile_s`` = first −
  second, ``ours_s`` = the second (a full run is long: 1 warm run, not 5). Peer: the CE-Tree
  full run with the same settings, in the same process, timed once (it has no compilation
  to speak of). ``thesis_s`` is the thesis' LAWER time (2780 s on a 3.2 GHz P4 Xeon),
  ``vs_thesis`` = thesis_s / ours_s (target ≥ 100), ``thesis_ratio`` its CE-Tree / LAWER ratio
  (59900 / 2780).

On a GPU the CE-Tree peers (scikit-learn, on the host CPU) are timed for N ≤ 15000 only and the
CE-Tree full run is left to the CPU run (minutes of host time that a device call cannot spare).

``quick``: N ∈ {1500, 3000} and a 3-cycle run of 2 + 2 episodes with L = 20. ``--sizes``: the
FQI-iteration rows at those N only (no full run), to split the benchmark across device calls.
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np

from mpjax.host.bench import Benchmark, Timing, register, row, time_jax, time_python
from mpjax.value import ce_fqi, fqi, lawer, online

SIZES = (1500, 15000, 50000)
QUICK_SIZES = (1500, 3000)
THESIS_LAWER_S, THESIS_TREE_S = 2780.0, 59900.0
GPU_PEER_MAX_N = 15000  # on a GPU host, the CE-Tree iteration peer is timed up to this N
D, D_A, RIDGE, TAU = (30.0, 3.0), (2.0,), 1e-3, 4.0


def _transitions(n: int, key) -> fqi.Transitions:
    k1, k2, k3 = jax.random.split(key, 3)
    s = jax.random.uniform(k1, (n, 2), minval=jnp.array([-jnp.pi, -8.0]), maxval=jnp.array([jnp.pi, 8.0]))
    a = jax.random.uniform(k2, (n, 1), minval=-5.0, maxval=5.0)
    s_next = s + 0.05 * jnp.concatenate([s[:, 1:], 2.0 * (9.81 * jnp.sin(s[:, :1]) + a)], axis=1)
    r = -(s[:, 0] ** 2) - 0.005 * a[:, 0] ** 2 + 0.01 * jax.random.normal(k3, (n,))
    return fqi.make_transitions(s, a, r, s_next)


def _iteration_rows(sizes, kernels) -> list[dict]:
    rows, peer = [], None
    for n, kernel in ((n, k) for n in sizes for k in kernels):
        data = _transitions(n, jax.random.PRNGKey(n))
        config = lawer.Config(n_iterations=1, kernel=kernel, n_neighbours=min(256, n))
        params = lawer.default_params(config, D, D_A, -5.0, 5.0, tau=TAU, ridge=RIDGE)
        prep = time_jax(lambda p, t: lawer.prepare(config, p, t), params, data)
        cache = lawer.prepare(config, params, data)
        zeros = jnp.zeros((n,), jnp.float32)
        v_s, v_n, _, _ = lawer.iteration(config, params, data, zeros, zeros, cache)  # a non-trivial V_k
        it = time_jax(lambda vs, vn, c: lawer.iteration(config, params, data, vs, vn, c)[:2], v_s, v_n, cache)
        if kernel == kernels[0]:
            peer = _tree_iteration(data, repeats=5) if (_on_cpu() or n <= GPU_PEER_MAX_N) else None
        rows.append(
            row(
                f"fqi-iteration N={n} kernel={kernel}",
                it,
                peer="CE-Tree FQI iteration (scikit-learn ExtraTrees + CE max, host CPU)" if peer else None,
                peer_s=peer.median_s if peer else None,
                n=n,
                kernel=config.mode(n),
                prepare_s=prep.median_s,
                prepare_compile_s=prep.compile_s,
                peer_runs_s=list(peer.times_s) if peer else None,
            )
        )
    return rows


def _on_cpu() -> bool:
    return jax.devices()[0].platform == "cpu"


def _tree_iteration(data, repeats: int) -> Timing:
    config = ce_fqi.make_config("tree", 2, 1, 1)
    params = ce_fqi.default_params(config, [-5.0], [5.0])
    return time_python(lambda: ce_fqi.fit(jax.random.PRNGKey(0), config, params, data), repeats=repeats, warmup=0)


def _full_run_rows(quick: bool) -> list[dict]:
    from tasks.experiments import lawer as exp

    setting = exp.SETTINGS["pendulum"]
    mode = exp.QUICK if quick else exp.FULL
    fixed, rand = exp.task_pair(setting, c2=0.005)
    cfg = exp.online_config(setting, mode)
    method, lparams = exp.build(setting, "LAWER", mode, fixed, per_cycle=cfg.per_cycle)
    walls = []
    for _ in range(2):
        t0 = time.perf_counter()
        out = online.run(jax.random.PRNGKey(0), fixed, rand, method, lparams, cfg)
        walls.append(time.perf_counter() - t0)
    ours = Timing(max(walls[0] - walls[1], 0.0), (walls[1],))
    peer_s, peer_return = None, None
    if _on_cpu():  # on a GPU host the CE-Tree run (minutes of scikit-learn) is the CPU JSON's peer
        tree, tparams = exp.build(setting, "CE-Tree", mode, fixed, per_cycle=cfg.per_cycle)
        t0 = time.perf_counter()
        peer_out = online.run(jax.random.PRNGKey(0), fixed, rand, tree, tparams, cfg)
        peer_s = time.perf_counter() - t0
        peer_return = float(peer_out["return"][-1])
    return [
        row(
            "full-run pendulum",
            ours,
            peer="CE-Tree full run (same settings, same process, 1 run)" if peer_s else None,
            peer_s=peer_s,
            cycles=cfg.n_cycles,
            episodes_per_cycle=cfg.n_fixed + cfg.n_random,
            fqi_iterations=mode.n_iterations or setting.n_iterations,
            lawer_kernel=f"neighbours K={exp.NEIGHBOURS}",
            final_return=float(out["return"][-1]),
            peer_final_return=peer_return,
            runs="ours: 1 warm run after 1 compiling run; peer: 1 run",
            thesis_s=THESIS_LAWER_S,
            vs_thesis=THESIS_LAWER_S / walls[1],
            thesis_ratio=THESIS_TREE_S / THESIS_LAWER_S,
        )
    ]


def run(quick: bool = False, sizes: tuple[int, ...] | None = None) -> list[dict]:
    explicit_sizes = sizes is not None  # --sizes: the FQI-iteration rows only (no full run)
    sizes = sizes or (QUICK_SIZES if quick else SIZES)
    for n in sizes:
        if not isinstance(n, int | np.integer) or n < 10:
            raise ValueError(f"sizes={sizes!r}: every N must be an integer >= 10")
    kernels = ("auto",) if quick else ("auto", "neighbours")
    rows = _iteration_rows(sizes, kernels)
    return rows if explicit_sizes else rows + _full_run_rows(quick)


register(
    Benchmark(
        name="lawer",
        description="LAWER (thesis Ch. 4): one FQI iteration at N samples and a full pendulum learning run, "
        "vs CE-Tree (scikit-learn Extra-Trees FQI with a CE max) in the same process.",
        run=run,
        notes=__doc__.split("\n\n", 1)[1].strip(),
    )
)
