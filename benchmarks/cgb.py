"""Benchmark ``cgb``: time of one CGB decision (``ask``, jitted) against a NumPy loop of the same ascent.

Problem: N samples x ~ U[0, 1]^d (seed 0) with rewards t = clip(f(x) + U(−0.05, 0.05), 0, 1),
f(x) = mean_i (½ + ½ sin(5 x_i + i)); the GP of :mod:`mpjax.grasping.cgb` with the paper's
σ_a = 0.75, prior mean 0, σ_s² = 0.1²/12 and ℓ = 0.08 (d = 1, the spec's benchmark range) or
ℓ = 0.3 (d = 6); box [0, 1]^d; capacity = N, so every one of the N samples starts an ascent.
Cases: N ∈ {10, 50, 200} for d = 1 and d = 6, and N = 100 for d = 6 (the GPU target case).

Ours: ``jax.jit(cgb.ask)`` in float32 with the default ``Config`` (``bound="posterior"``,
``step="auto"``: for d = 6 ``"newton"`` (Δ, 8Δ and the Newton steps of shifts 10⁻⁴, 10⁻²), for
d = 1 ``"expand"`` (factors 8 and 64); ``check_every`` = 4, m = 1, tolerance 10⁻⁴, at
most 200 steps, 3 radii); the compile time is apart, the run time
is the median of ≥ 5 runs ended by ``block_until_ready``. One decision includes conditioning
(L⁻¹, Γ and the RKHS norm, O(N³)) and all N ascents, vmapped.

Peer: the same decision in NumPy/SciPy, float64 (:func:`numpy_ask`): the same L⁻¹, the same
step rule (the posterior bound with the same radius ladder, truncation, box clipping, the
expanded candidates and, for ``"newton"``, the shifted Newton candidates on the exact Hessian,
acceptance test and stopping rule),
vectorised over starts (one NumPy step per iteration for all starts still running). It is the
honest like-for-like peer: the same algorithm in the array library a NumPy user would write it
in; ``peer_merit`` (its M(x*)) and ``merit`` (ours, re-evaluated in float64 by the peer's model)
show that both decide alike.

Paper (Table 1, spec §6.1): 2.9 s per decision in 1-D (N ≤ 55) and an estimated 17.6 s in 6-D,
0.65 s with the search parallelised; ``paper_ratio`` = paper time / ours (d = 1: 2.9 s, d = 6:
17.6 s) and ``paper_parallel_ratio`` = 0.65 s / ours (d = 6). Targets (issue 9): ≤ 10 ms for d = 6,
N = 100 on a GPU; ≥ 100× faster than the paper on a 2-core CPU.

``--quick``: N = 10 only (d = 1 and 6).
"""

from __future__ import annotations

import math

import jax
import numpy as np
from scipy.linalg import cholesky, solve_triangular

from mpjax.grasping import cgb
from mpjax.host.bench import Benchmark, register, row, time_jax, time_python

SIZES = (10, 50, 200)
EXTRA = ((6, 100),)  # the GPU target case
QUICK_SIZES = (10,)
DIMS = (1, 6)
LENGTHSCALE = {1: 0.08, 6: 0.3}
PAPER_S = {1: 2.9, 6: 17.6}  # Table 1
PAPER_PARALLEL_S = 0.65  # 6-D, parallelised (§4.1.2)


def problem(n: int, d: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(x (n, d), t (n,)) of the module docstring."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(0.0, 1.0, (n, d))
    f = np.mean(0.5 + 0.5 * np.sin(5.0 * x + np.arange(d)[None, :]), axis=1)
    return x, np.clip(f + rng.uniform(-0.05, 0.05, n), 0.0, 1.0)


# ---------------------------------------------------------------------------------------
# The peer: the same ascent in NumPy (float64)


def _h(w):
    return np.maximum(1.0, np.abs(w - 1.0)) * np.exp(-0.5 * w)


def numpy_ask(config: cgb.Config, x, t, lengthscale, signal_var, noise_var, exploration=1.0, low=0.0, high=1.0):
    """One CGB decision in NumPy: the ascent of :func:`mpjax.grasping.cgb.ascend` from every sample.

    Returns:
      (action (d,), its merit, the mean number of accepted steps, the posterior function
      z (S, d) -> (M (S,), ∇_ξ M (S, d), μ (S,))).
    """
    n, d = x.shape
    ls = np.broadcast_to(np.asarray(lengthscale, np.float64), (d,))
    eta = x / ls
    sq = np.sum((eta[:, None, :] - eta[None, :, :]) ** 2, -1)
    kmat = signal_var * np.exp(-0.5 * sq)
    chol = cholesky(kmat + noise_var * np.eye(n), lower=True)
    linv = solve_triangular(chol, np.eye(n), lower=True)
    alpha = linv.T @ (linv @ t)
    mean_norm = math.sqrt(max(float(alpha @ kmat @ alpha), 0.0))
    q_global = math.sqrt(3.0 * signal_var) * mean_norm
    u_sigma = exploration * math.sqrt(3.0 * signal_var)
    weight = signal_var * np.abs(alpha)
    radii = np.asarray(config.radii)
    factors = np.asarray(config.factors)

    def posterior(z):
        diff = z[:, None, :] - x[None, :, :]
        k = signal_var * np.exp(-0.5 * np.sum((diff / ls) ** 2, -1))
        w = k @ linv.T
        beta = w @ linv
        mean = k @ alpha
        var = np.maximum(signal_var - np.sum(w * w, -1), 0.0)
        dk = -(diff / ls**2) * k[..., None]
        gmean = np.einsum("snd,n->sd", dk, alpha)
        gvar = -2.0 * np.einsum("snd,sn->sd", dk, beta)
        std = np.sqrt(var)
        gstd = np.where(std[:, None] > 0, gvar / (2.0 * np.where(std > 0, std, 1.0)[:, None]), 0.0)
        return mean + exploration * std, (gmean + exploration * gstd) * ls, mean

    shifts = np.asarray(config.shifts)
    newton = config.rule == "newton"

    def hessian(z):  # ∇²_ξ M (S, d, d), the module docstring of mpjax.grasping.cgb
        delta = (z[:, None, :] - x[None, :, :]) / ls
        k = signal_var * np.exp(-0.5 * np.sum(delta**2, -1))
        w = k @ linv.T
        beta = w @ linv
        var = np.maximum(signal_var - np.sum(w * w, -1), 0.0)
        std = np.sqrt(var)
        jac = np.einsum("ij,sjd->sid", linv, -delta * k[..., None])
        eye = np.eye(d)
        ak, bk = alpha * k, beta * k
        h_mean = np.einsum("sn,sni,snj->sij", ak, delta, delta) - ak.sum(-1)[:, None, None] * eye
        h_var = -2.0 * (
            np.einsum("sni,snj->sij", jac, jac)
            + np.einsum("sn,sni,snj->sij", bk, delta, delta)
            - bk.sum(-1)[:, None, None] * eye
        )
        g_var = 2.0 * np.einsum("snd,sn->sd", delta * k[..., None], beta)
        safe = np.where(std > 0, std, 1.0)[:, None, None]
        h_std = np.where(
            std[:, None, None] > 0, h_var / (2 * safe) - g_var[:, :, None] * g_var[:, None, :] / (4 * safe**3), 0.0
        )
        return h_mean + exploration * h_std

    z = x.copy()
    merit, grad, _ = posterior(z)
    running = np.ones(n, bool)
    steps = np.zeros(n, int)
    while running.any():
        idx = np.flatnonzero(running)
        zr, g = z[idx], grad[idx]
        rho = np.sqrt(np.sum((zr[:, None, :] / ls - eta[None]) ** 2, -1))  # (S, N)
        lo = np.maximum(rho[:, None, :] - radii[None, :, None], 0.0) ** 2
        hi = (rho[:, None, :] + radii[None, :, None]) ** 2
        sup = np.maximum(_h(lo), _h(np.clip(3.0, lo, hi)))
        q_mean = np.minimum(np.sum(weight * sup, -1), q_global)  # (S, K)
        u = q_mean + u_sigma
        gnorm = np.linalg.norm(g, axis=1)
        length = np.max(np.minimum(gnorm[:, None] / u, radii[None, :]), axis=1)
        lengths = np.minimum(factors[None, :] * length[:, None], config.max_step)  # (S, C), c = 1 first
        scale = np.where(gnorm > 0, 1.0 / np.where(gnorm > 0, gnorm, 1.0), 0.0)
        step_xi = lengths[..., None] * (scale[:, None] * g)[:, None, :]  # (S, C, d)
        if newton:  # shifted Newton steps on the free coordinates
            free = ~(((zr <= low) & (g < 0)) | ((zr >= high) & (g > 0)))
            h = np.where(free[:, :, None] & free[:, None, :], hessian(zr), 0.0)
            h = h - np.einsum("si,ij->sij", np.where(free, 0.0, 1.0), np.eye(d))
            ev, vec = np.linalg.eigh(h)
            u_k = u[np.arange(len(idx)), np.argmax(np.minimum(gnorm[:, None] / u, radii[None, :]), axis=1)]
            lam = np.maximum(ev[:, -1], 0.0)[:, None] + shifts[None, :] * u_k[:, None]  # (S, K)
            coef = np.einsum("sdi,sd->si", vec, np.where(free, g, 0.0))[:, None, :] / (lam[:, :, None] - ev[:, None, :])
            s_n = np.einsum("ski,sdi->skd", coef, vec) * free[:, None, :]
            norm = np.linalg.norm(s_n, axis=-1, keepdims=True)
            s_n = s_n * np.minimum(1.0, config.max_step / np.where(norm > 0, norm, 1.0))
            s_n = np.where(np.all(np.isfinite(s_n), -1, keepdims=True), s_n, 0.0)
            step_xi = np.concatenate([step_xi, s_n], axis=1)
        cand = np.clip(zr[:, None, :] + ls * step_xi, low, high)
        m_c, g_c, _ = posterior(cand.reshape(-1, d))
        m_c, g_c = m_c.reshape(len(idx), -1), g_c.reshape(len(idx), -1, d)
        pick = np.argmax(np.where(np.isfinite(m_c), m_c, -np.inf), axis=1)
        rows = np.arange(len(idx))
        z_new, m_new, g_new = cand[rows, pick], m_c[rows, pick], g_c[rows, pick]
        ok = np.isfinite(m_new) & (m_new >= merit[idx])
        step = np.linalg.norm((z_new - zr) / ls, axis=1)
        steps[idx] += ok
        z[idx[ok]], merit[idx[ok]], grad[idx[ok]] = z_new[ok], m_new[ok], g_new[ok]
        stop = ~ok | (step < config.tolerance) | (steps[idx] >= config.max_ascent_steps)
        running[idx[stop]] = False
    best = int(np.argmax(np.where(np.isfinite(merit), merit, -np.inf)))
    return z[best], float(merit[best]), float(steps.mean()), posterior


# ---------------------------------------------------------------------------------------


def _case(n: int, d: int) -> dict:
    config = cgb.Config(n_dims=d, capacity=n)
    params = cgb.default_params(config, 0.0, 1.0, lengthscale=LENGTHSCALE[d])
    x, t = problem(n, d)
    state = cgb.init(config, params, x, t)
    key = jax.random.key(0)

    def decide(state):
        return cgb.ask(key, config, params, state)

    timing = time_jax(decide, state, repeats=15)  # cheap; 2-core CPU runs are bimodal (16 vs 30 ms)
    action, info = jax.jit(decide)(state)
    gp = params.gp
    peer_args = (config, x, t, LENGTHSCALE[d], float(gp.signal_var), float(gp.noise_var))
    _, peer_merit, peer_steps, peer_post = numpy_ask(*peer_args)
    peer = time_python(lambda: numpy_ask(*peer_args))
    ours_merit64 = float(peer_post(np.asarray(action, np.float64)[None])[0][0])
    extra = dict(
        n_samples=n,
        n_dims=d,
        dtype=str(state.gp.x.dtype),
        merit=ours_merit64,
        peer_merit=peer_merit,
        ascent_steps=float(info["ascent_steps"]),
        ascent_steps_max=int(info["ascent_steps_max"]),
        peer_ascent_steps=peer_steps,
        n_maxima=int(info["n_maxima"]),
        exploitation=float(info["exploitation"]),
        paper_s=PAPER_S[d],
        paper_ratio=PAPER_S[d] / timing.median_s,
        paper_parallel_ratio=PAPER_PARALLEL_S / timing.median_s if d == 6 else None,
        ms_per_decision=timing.median_s * 1e3,
    )
    return row(
        f"CGB decision d={d} N={n} (float32)",
        timing,
        "NumPy/SciPy float64, the same ascent vectorised over starts",
        peer.median_s,
        **extra,
    )


def run(quick: bool, sizes: tuple[int, ...] | None = None) -> list[dict]:
    ns = sizes or (QUICK_SIZES if quick else SIZES)
    cases = [(n, d) for d in DIMS for n in ns]
    if not quick and sizes is None:
        cases += [(n, d) for d, n in EXTRA]
    with jax.default_matmul_precision("highest"):
        return [_case(n, d) for n, d in cases]


register(
    Benchmark(
        name="cgb",
        description="One Continuum Gaussian Bandits decision (s): ascents from all N samples, jitted and "
        "vmapped, vs the same ascent in NumPy; ratios to the paper's 2.9 s (1-D) / 17.6 s (6-D).",
        run=run,
        notes=__doc__.split("\n\n", 1)[1].strip(),
    )
)

__all__ = ["numpy_ask", "problem", "run"]
