"""Kill-and-resume harness (issue 26, item 2): SIGKILL a command at random points, resume, compare.

A *target* is a command line that writes a result file under its output folder ``OUT`` (each
reproduction's quick mode: ``mpjax reproduce NAME --quick --out OUT`` writes
``OUT/NAME/results.json``). For a target:

1. :func:`run_clean` runs it once uninterrupted (its result is the reference; item 5 runs it
   twice and requires the two results bit-identical);
2. :func:`kill_campaigns` starts it in a fresh ``OUT`` and SIGKILLs it, again and again in the
   same ``OUT`` (each start resumes from what the killed ones left), until it completes; then
   the completed result is compared with the reference. A campaign that completes before
   enough kills were made is followed by another in a fresh ``OUT``, until ``kills`` kills were
   made in all. Kills come at a uniformly random time in ``[0.1, 1] x`` the clean wall time, or
   (every ``write_every``-th kill, for targets that checkpoint) the moment an orbax temporary
   checkpoint folder (``*.orbax-checkpoint-tmp*``) appears under ``OUT``: a kill mid-write.

Results are compared after :func:`canonical`, which drops what legitimately differs between
two runs: the wall time, the commit/device/version stamps, and every key naming a duration
(:data:`TIMING_KEY`). Everything else must be equal: on the CPU, bit-identical floats.

Used by ``tests/reliability/test_kill_resume.py`` (a few kills, the quickest reproduction) and
``scripts/kill_resume.py`` (every quick reproduction, >= 10 kills each).
"""

from __future__ import annotations

import dataclasses
import json
import os
import random
import re
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]

# keys of results.json that name a duration or a rate (they differ between any two runs)
TIMING_KEY = re.compile(r"(^|_)(wall|time|seconds|elapsed|runtime|compile)(_|$)|_s$|per_s|steps_per|speed", re.I)
STAMPS = ("wall_time_s", "commit", "device", "versions")
TMP_MARK = ".orbax-checkpoint-tmp"


@dataclasses.dataclass(frozen=True)
class Target:
    """A command (``argv``, ``"{out}"`` standing for the output folder) whose result is ``OUT/<result>``."""

    name: str
    argv: tuple[str, ...]
    result: str  # path of the result file under the output folder

    @classmethod
    def reproduction(cls, name: str) -> Target:
        """``mpjax reproduce NAME --quick --out OUT``, result ``OUT/NAME/results.json``."""
        return cls(name, ("-m", "mpjax.cli", "reproduce", name, "--quick", "--out", "{out}"), f"{name}/results.json")

    def command(self, out: Path) -> list[str]:
        return [sys.executable, *(a.replace("{out}", str(out)) for a in self.argv)]


def environment(extra: dict[str, str] | None = None) -> dict[str, str]:
    """The runs' environment: this tree first on the path, the CPU, and the code id pinned
    (``MPJAX_COMMIT``), so that a commit made while a campaign runs does not move the
    reproductions' run folders (named by the code id) and turn a resume into a fresh start."""
    from mpjax.host.bench import code_id

    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env.setdefault("JAX_PLATFORMS", "cpu")
    env.setdefault("MPJAX_COMMIT", code_id())
    env.update(extra or {})
    return env


def start(target: Target, out: Path, env: dict[str, str]) -> subprocess.Popen:
    """Start ``target`` into ``out``; its stderr goes to ``out``'s sibling ``<out>.stderr``
    (a file, not a pipe: a long run's output would fill a pipe nobody reads while it runs)."""
    out.mkdir(parents=True, exist_ok=True)
    with stderr_path(out).open("w") as err:
        return subprocess.Popen(target.command(out), cwd=out.parent, env=env, stdout=subprocess.DEVNULL, stderr=err)


def stderr_path(out: Path) -> Path:
    return out.parent / f"{out.name}.stderr"


def finish(proc: subprocess.Popen, out: Path) -> str:
    """Wait for ``proc`` and return its stderr."""
    proc.wait()
    return stderr_path(out).read_text(errors="replace")


def run_clean(target: Target, out: Path, env: dict[str, str] | None = None) -> dict[str, Any]:
    """Run ``target`` uninterrupted into ``out``: ``{rc, wall_s, result, checkpoints, stderr}``."""
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    proc = start(target, out, env or environment())
    err = finish(proc, out)
    wall = time.perf_counter() - t0
    path = out / target.result
    return {
        "rc": proc.returncode,
        "wall_s": wall,
        "result": json.loads(path.read_text()) if path.exists() else None,
        "checkpoints": any(out.rglob("checkpoints")),
        "stderr": err[-2000:],
    }


def _tmp_checkpoint_appeared(out: Path) -> bool:
    return any(TMP_MARK in d for _, dirs, _ in os.walk(out) for d in dirs)


def kill_once(proc: subprocess.Popen, out: Path, mode: str, delay: float, poll_s: float = 0.002) -> bool:
    """SIGKILL ``proc`` after ``delay`` s (``mode="time"``) or when a temporary checkpoint folder
    appears under ``out`` (``mode="write"``, ``delay`` then caps the wait). True if it was killed
    (False: it finished first)."""
    t0 = time.perf_counter()
    while proc.poll() is None:
        elapsed = time.perf_counter() - t0
        due = elapsed >= delay if mode == "time" else _tmp_checkpoint_appeared(out) or elapsed >= delay
        if due:
            proc.send_signal(signal.SIGKILL)
            proc.wait()
            return True
        time.sleep(poll_s if mode == "write" else min(0.05, max(0.0, delay - elapsed)))
    return False


def canonical(result: Any) -> Any:
    """``result`` without what two runs of the same code legitimately differ in (see the module docstring)."""
    if isinstance(result, dict):
        return {k: canonical(v) for k, v in result.items() if k not in STAMPS and not TIMING_KEY.search(k)}
    if isinstance(result, list):
        return [canonical(v) for v in result]
    return result


def differences(a: Any, b: Any, path: str = "", limit: int = 10) -> list[str]:
    """Paths (``data.x[3]``) at which two canonical results differ, at most ``limit``."""
    return [d.removeprefix(".") for d in _differences(a, b, path, limit)]


def _differences(a: Any, b: Any, path: str, limit: int) -> list[str]:
    out: list[str] = []
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                out.append(f"{path}.{k} (only in {'first' if k in a else 'second'})")
            else:
                out += _differences(a[k], b[k], f"{path}.{k}", limit - len(out))
            if len(out) >= limit:
                break
    elif isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            out += _differences(x, y, f"{path}[{i}]", limit - len(out))
            if len(out) >= limit:
                break
    elif a != b and not (isinstance(a, float) and isinstance(b, float) and a != a and b != b):  # NaN == NaN here
        out.append(f"{path}: {str(a)[:60]} != {str(b)[:60]}")
    return out[:limit]


def kill_campaigns(
    target: Target,
    workdir: Path,
    reference: dict,
    clean_wall_s: float,
    kills: int,
    *,
    seed: int = 0,
    write_every: int = 3,
    checkpoints: bool = True,
    max_starts: int | None = None,
    env: dict[str, str] | None = None,
) -> dict[str, Any]:
    """Kill ``target`` ``kills`` times over one or more campaigns (see the module docstring).

    Returns ``{kills, kills_during_write, starts, campaigns: [{kills, completed, identical,
    differences, notices}], all_identical}``; ``notices`` are the resumed runs' ``mpjax:``
    stderr lines (damaged checkpoints set aside, stale locks taken over).
    """
    env = env or environment()
    rng = random.Random(seed)
    max_starts = max_starts or 4 * kills + 8
    made, during_write, starts = 0, 0, 0
    campaigns: list[dict[str, Any]] = []
    want = canonical(reference)
    while made < kills and starts < max_starts:
        out = workdir / f"campaign{len(campaigns)}"
        campaign: dict[str, Any] = {"kills": 0, "completed": False, "notices": []}
        while starts < max_starts:
            proc = start(target, out, env)
            starts += 1
            write = checkpoints and made < kills and (made + 1) % write_every == 0
            if made >= kills:  # enough kills: let this start complete
                killed = False
            elif write:
                killed = kill_once(proc, out, "write", delay=2 * clean_wall_s)
            else:
                killed = kill_once(proc, out, "time", delay=rng.uniform(0.1, 1.0) * clean_wall_s)
            if killed:
                made += 1
                during_write += write
                campaign["kills"] += 1
                continue
            err = finish(proc, out)
            campaign["notices"] += [line for line in err.splitlines() if line.startswith("mpjax:")][-10:]
            campaign["rc"] = proc.returncode
            path = out / target.result
            if proc.returncode == 0 and path.exists():
                got = canonical(json.loads(path.read_text()))
                campaign["completed"] = True
                campaign["differences"] = differences(want, got)
                campaign["identical"] = not campaign["differences"]
            else:
                campaign["stderr"] = err[-1500:]
                campaign["identical"] = False
            break
        campaigns.append(campaign)
    return {
        "kills": made,
        "kills_during_write": during_write,
        "starts": starts,
        "campaigns": campaigns,
        "all_identical": bool(campaigns) and all(c.get("identical") for c in campaigns),
    }
