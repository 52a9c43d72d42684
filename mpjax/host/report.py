"""The ``mpjax reproduce`` output contract: claims, ``results.json``, ``report.md``, figures.

Every reproduction writes ``DIR/NAME/report.md``, ``DIR/NAME/results.json`` and its PNG
figures. ``results.json`` is

    {"experiment", "quick", "device", "versions", "wall_time_s"[, "partial"],
     "claims": [{"id", "description", "paper", "ours", "band", "pass"[, "seed_sensitive", "reason"]}], ...}

with one claim per number or ordering the seed reports; ``pass`` is computed from ``ours``
and the band, never written by hand: an experiment declares its claims as a table and
:func:`mpjax.host.claims.evaluate` judges it (:class:`Claim` lives there).
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path
from typing import Any

from mpjax.host.bench import commit, device, versions, wall_segments
from mpjax.host.claims import Claim, cell, mark, markdown_table
from mpjax.host.jsonio import dumps

__all__ = ["Claim", "Report", "read_all", "status", "write", "write_index"]


@dataclasses.dataclass
class Report:
    """What an experiment returns; the CLI writes it."""

    experiment: str
    quick: bool
    claims: list[Claim]
    summary_md: str = ""
    figures: dict[str, Any] = dataclasses.field(default_factory=dict)  # name -> matplotlib Figure
    data: dict[str, Any] = dataclasses.field(default_factory=dict)
    # what a partial report (``mpjax reproduce NAME --partial``) still lacks, one line; "" when complete
    partial: str = ""


def write(report: Report, out_dir: str | os.PathLike, wall_time_s: float, rev: str | None = None) -> tuple[Path, str]:
    """Write results.json, report.md and the figures; returns (directory, markdown).

    ``rev``: the commit of the code that ran, read when the run started (default: read now — a
    long run's working tree may have moved on by the time it ends)."""
    folder = Path(out_dir) / report.experiment
    folder.mkdir(parents=True, exist_ok=True)
    for name, fig in report.figures.items():
        fig.savefig(folder / f"{name}.png", dpi=110, bbox_inches="tight")
    claims = [c.to_json() for c in report.claims]
    dev, vers, rev = device(), versions(), commit() if rev is None else rev
    results = {
        "experiment": report.experiment,
        "quick": report.quick,
        "device": dev,
        "versions": vers,
        "commit": rev,
        "wall_time_s": wall_time_s,
        "claims": claims,
        "data": report.data,
    }
    if report.partial:
        results["partial"] = report.partial
    (folder / "results.json").write_text(dumps(results, indent=2) + "\n")
    n_pass = sum(c["pass"] for c in claims)
    lines = [
        f"# Reproduction `{report.experiment}`"
        + (" (quick)" if report.quick else "")
        + (" (partial)" if report.partial else ""),
        "",
        *([f"**Partial** — not yet learned: {report.partial}", ""] if report.partial else []),
        f"{n_pass}/{len(claims)} claims pass. Device: {dev['kind']}; "
        f"jax {vers['jax']}; commit `{rev}`; {wall_time_s:.1f} s.",
        "",
        *markdown_table(report.claims),
    ]
    if report.summary_md:
        lines += ["", report.summary_md.strip()]
    for name in report.figures:
        lines += ["", f"![{name}]({name}.png)"]
    markdown = "\n".join(lines) + "\n"
    (folder / "report.md").write_text(markdown)
    write_index(out_dir)
    return folder, markdown


def _device(res: dict) -> str:
    """The device of the process that wrote the results, and where its learners ran if elsewhere
    (``wall_segments`` in its data: a study learned on a GPU, finished on a CPU)."""
    kind = res.get("device", {}).get("kind", "?")
    learned = sorted({s["device"] for _, segs in wall_segments(res.get("data", {})) for s in segs} - {kind})
    return f"{kind} (learned on {', '.join(learned)})" if learned else kind


def status(res: dict) -> dict[str, Any]:
    """One reproduction's standing from its ``results.json``: mode, commit, device, wall time, score."""
    claims = res["claims"]
    return {
        "experiment": res["experiment"],
        "mode": ("quick" if res["quick"] else "full") + (", partial" if res.get("partial") else ""),
        "commit": str(res.get("commit") or "?")[:8],
        "device": _device(res),
        "wall_s": float(res.get("wall_time_s", float("nan"))),
        "passed": sum(bool(c["pass"]) for c in claims),
        "claims": len(claims),
        "seed_sensitive": sum(bool(c.get("seed_sensitive")) for c in claims),
        "explained": sum(bool(c.get("reason")) for c in claims if not c["pass"]),
    }


def read_all(out_dir: str | os.PathLike) -> list[dict]:
    """Every ``*/results.json`` under ``out_dir`` and the sub-experiments' ``*/*/results.json`` (a
    part run alone, e.g. ``lawer/tau``), by path (unreadable files are skipped)."""
    found = []
    root = Path(out_dir)
    for path in sorted([*root.glob("*/results.json"), *root.glob("*/*/results.json")]):
        try:
            res = json.loads(path.read_text())
            if not isinstance(res["claims"], list):  # not a reproduction's results file
                continue
        except (OSError, ValueError, KeyError, TypeError):
            continue
        res["_folder"] = path.parent.relative_to(root).as_posix()
        found.append(res)
    return found


def write_index(out_dir: str | os.PathLike) -> Path:
    """Regenerate ``out_dir/README.md``: a standing table (mode, commit, device, wall time, score) and
    every reproduction's claims with pass/fail and, for each miss, the one-line reason where known."""
    out_dir = Path(out_dir)
    found = read_all(out_dir)
    lines = [
        "# Reproductions",
        "",
        "Generated by `mpjax reproduce` from the `*/results.json` files in this folder. A claim judged on",
        "a spread (a mean over trials) passes only when its whole 95 % interval meets the band;",
        "❌ seed-sensitive marks one whose interval straddles the band's edge.",
        "",
        "| experiment | mode | commit | device | wall time | claims passed | seed-sensitive | misses explained |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for res in found:
        st = status(res)
        misses = st["claims"] - st["passed"]
        lines.append(
            f"| [{res['_folder']}]({res['_folder']}/report.md) | {st['mode']} | `{st['commit']}` | {st['device']} | "
            f"{st['wall_s']:.0f} s | {st['passed']}/{st['claims']} | {st['seed_sensitive']} | "
            f"{st['explained']}/{misses} |"
        )
    lines += [
        "",
        "| experiment | claim | paper | ours | pass | why it misses |",
        "|---|---|---|---|---|---|",
    ]
    for res in found:
        name = f"[{res['_folder']}]({res['_folder']}/report.md)"
        for i, c in enumerate(res["claims"]):
            head = name if i == 0 else ""
            lines.append(
                f"| {head} | {c['id']} | {cell(c['paper'])} | {cell(c['ours'])} | {mark(c)} | {c.get('reason', '')} |"
            )
    index = out_dir / "README.md"
    index.write_text("\n".join(lines) + "\n")
    return index
