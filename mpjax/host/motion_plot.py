"""Figures of recorded motion: stick figures of a planar chain, joint and torque trajectories.

The kind of figure the thesis draws of a learned movement: snapshots of the chain's postures
at a few times side by side (Fig. 10.6: the 4-link balancer at t = 0.1, 0.6, … 2.1 s; Fig. 7.4(b):
the swing-up's postures, bold at chosen times), and the joint angles and the torques over time
of many noisy roll-outs, their mean and a ±1 std band (Fig. 8.8(b), (c); Fig. 7.4(a)).

Notation: E episodes, T steps (times (T,), seconds), J chain points (the pivot, the joints and
the chain's end; world x horizontal, y up, m), S state entries, A actions.

* :func:`plot_motion` -- one PNG. With ``points`` (E, T, J, 2): a strip of snapshots of episode 0
  (its postures at ``n_snapshots`` times spread over its length, each drawn beside the last,
  its earlier postures since the previous snapshot drawn faint behind it, the path of the chain's
  end dotted), then the angles (``states[..., :n_angles]``) and the actions over time. Without
  ``points`` (a point mass, a bandit): the states and the actions over time.

Steps after an episode's end (``valid`` False) are left out of every panel and statistic. Pure
host code over NumPy arrays; the task-specific kinematics that give ``points`` live with the
tasks (``tasks.task_render``).

Reference: G. Neumann, PhD thesis (TU Graz 2012), Figs. 7.4, 8.8, 10.6.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np


def _check(times: np.ndarray, values: np.ndarray, valid: np.ndarray, name: str) -> None:
    if values.ndim < 3 or values.shape[1] != times.shape[0] or values.shape[:2] != valid.shape:
        raise ValueError(
            f"{name} has shape {values.shape}: allowed is (E, T={times.shape[0]}, ...) like valid {valid.shape}"
        )


def snapshot_steps(length: int, n: int) -> np.ndarray:
    """``n`` steps spread evenly over 0 … length − 1 (fewer for a short episode), the last included."""
    if length < 1:
        raise ValueError(f"length={length!r}: allowed is an integer >= 1")
    return np.unique(np.round(np.linspace(0, length - 1, max(1, n))).astype(int))


def _band(ax, times: np.ndarray, values: np.ndarray, valid: np.ndarray, labels: Sequence[str], unit: str) -> None:
    """Each column of ``values`` (E, T, K): the episodes thin, their mean and ±1 std (where ≥ 2 are valid)."""
    import matplotlib.pyplot as plt

    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    masked = np.where(valid[..., None], values, np.nan)  # NaN: matplotlib leaves the steps out
    count = valid.sum(axis=0)
    for k in range(values.shape[-1]):
        c = colors[k % len(colors)]
        for episode in masked[..., k][:20]:  # 20 thin lines say enough about the spread
            ax.plot(times, episode, color=c, lw=0.4, alpha=0.35)
        column = np.where(valid, values[..., k], 0.0)
        safe = np.maximum(count, 1)
        mean = np.where(count > 0, column.sum(axis=0) / safe, np.nan)
        std = np.sqrt(np.where(valid, (values[..., k] - mean) ** 2, 0.0).sum(axis=0) / safe)
        ax.plot(times, mean, color=c, lw=1.6, label=labels[k] if k < len(labels) else f"{k}")
        several = count >= 2
        if several.any():
            ax.fill_between(times, mean - std, mean + std, where=several, color=c, alpha=0.15, lw=0)
    ax.set_xlabel("t (s)", fontsize=8)
    ax.set_ylabel(unit, fontsize=8)
    ax.legend(fontsize=7, loc="best", ncol=min(4, values.shape[-1]))
    ax.tick_params(labelsize=7)
    ax.grid(alpha=0.3)


def _strip(ax, times: np.ndarray, points: np.ndarray, length: int, n_snapshots: int) -> None:
    """Episode 0's postures (T, J, 2) at the snapshot steps side by side (Fig. 10.6)."""
    steps = snapshot_steps(length, n_snapshots)
    pts = points[:length]
    span = pts[..., 0].max() - pts[..., 0].min()
    reach = float(np.max(np.linalg.norm(pts - pts[:, :1], axis=-1)))
    shift = max(span, reach) * 1.15 + 1e-9
    previous = 0
    for i, step in enumerate(steps):
        dx = np.array([i * shift, 0.0])
        every = max(1, (step - previous) // 12)  # at most a dozen faint postures between two snapshots
        for s in range(previous, step, every):  # the postures since the last snapshot, faint
            ax.plot(*(pts[s] + dx).T, color="0.75", lw=0.6, zorder=1)
        ax.plot(*(pts[: step + 1, -1] + dx).T, ":", color="tab:orange", lw=0.8, zorder=2)
        ax.plot(*(pts[step] + dx).T, "-o", color="k", lw=2.2, ms=3.5, zorder=3)
        ax.plot(*(pts[step, 0] + dx), "s", color="tab:blue", ms=6, zorder=4)
        ax.annotate(
            f"t = {times[step]:.2f} s",
            (pts[step, 0, 0] + dx[0], pts[..., 1].min()),
            xytext=(0, -14),
            textcoords="offset points",
            ha="center",
            fontsize=7,
        )
        previous = step
    ax.axhline(0.0, color="0.6", lw=0.5, zorder=0)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xticks([])
    ax.tick_params(labelsize=7)
    ax.set_ylabel("height (m)", fontsize=8)


def plot_motion(
    path: str | os.PathLike,
    times: np.ndarray,
    states: np.ndarray,
    actions: np.ndarray,
    valid: np.ndarray,
    *,
    points: np.ndarray | None = None,
    n_angles: int = 0,
    state_names: Sequence[str] = (),
    action_names: Sequence[str] = (),
    title: str = "",
    n_snapshots: int = 6,
) -> Path:
    """Write the motion figure (module docstring) as a PNG and return its path.

    Args:
      times: (T,) step times (s).
      states: (E, T, S) the state before each step.
      actions: (E, T, A) the applied actions.
      valid: (E, T) bool, step t belongs to the episode.
      points: (E, T, J, 2) chain points per step, or None (no stick figure).
      n_angles: the first ``n_angles`` states are the joint angles (rad) drawn under the strip.
      state_names, action_names: legend labels.
      title: the figure's title.
      n_snapshots: postures in the strip.

    Raises:
      ValueError: shapes that do not fit together, a path not ending in ``.png``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    if path.suffix.lower() != ".png":
        raise ValueError(f"path={str(path)!r}: allowed suffix is .png")
    times, valid = np.asarray(times, float), np.asarray(valid, bool)
    states, actions = np.asarray(states, float), np.asarray(actions, float)
    _check(times, states, valid, "states")
    _check(times, actions, valid, "actions")
    length = int(valid[0].sum())
    if length < 1:
        raise ValueError("valid[0] is all False: episode 0 has no step to draw")
    if points is None:
        fig, axes = plt.subplots(2, 1, figsize=(8, 5.6), squeeze=False)
        ax_states, ax_actions = axes[0, 0], axes[1, 0]
        _band(ax_states, times, states, valid, state_names, "state")
        ax_states.set_title("states", fontsize=9)
    else:
        points = np.asarray(points, float)
        if points.ndim != 4 or points.shape[:2] != valid.shape or points.shape[-1] != 2:
            raise ValueError(f"points has shape {points.shape}: allowed is (E, T, J, 2) with (E, T) = {valid.shape}")
        if not 0 < n_angles <= states.shape[-1]:
            raise ValueError(f"n_angles={n_angles!r}: allowed is 1..{states.shape[-1]} with points")
        fig = plt.figure(figsize=(9, 8.2))
        grid = fig.add_gridspec(3, 1, height_ratios=[1.3, 1, 1])
        ax_strip, ax_states, ax_actions = (fig.add_subplot(grid[i]) for i in range(3))
        _strip(ax_strip, times, points[0], length, n_snapshots)
        ax_strip.set_title("postures of episode 0 (faint: the steps between; dotted: the chain's end)", fontsize=9)
        _band(ax_states, times, states[..., :n_angles], valid, state_names, "angle (rad)")
        ax_states.set_title("joint angles", fontsize=9)
    _band(ax_actions, times, actions, valid, action_names, "action")
    ax_actions.set_title("controls (torques)" if points is not None else "actions", fontsize=9)
    n = valid.shape[0]
    fig.suptitle(f"{title}\n{n} episode{'s' if n > 1 else ''}: thin lines; mean ± 1 std", fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


__all__ = ["plot_motion", "snapshot_steps"]
