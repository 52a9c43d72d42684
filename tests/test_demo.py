"""The main job (``make demo``) runs end to end for every registered task.

One module-scoped run of ``mpjax demo --quick`` — every registered analytic task and the first
MJX twin (the demo's default; ``--all-mjx`` adds the other twins, whose float32 programs cost
15–40 s each to compile on a 2-core CPU and whose physics tests/test_sim.py cross-checks in
float64) through the demo's own code path, both quick reproductions — is shared by the tests
below, so a new task or reproduction that breaks the demo fails here. It also carries the checks of the two
reproductions' output contracts (``pmp-via-point`` and ``balance-push``), which is why no
other test runs them.

Its tests share the xdist group ``"demo"`` (tests/conftest.py) with the tests that reuse the
demo's compiled rollouts (tests/test_tasks.py, tests/test_sim.py), so all of them run on one worker.
"""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from mpjax import cli
from mpjax.host import study
from tasks import registry

MJX_TWINS = [n for n in registry.names() if n.endswith("-mjx")]  # tasks.mjx_tasks' entries
DEMO_TASKS = [n for n in registry.names() if n not in MJX_TWINS[1:]]  # what ``demo`` shows without --all-mjx


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    """``(exit code, stdout, out dir, working dir)`` of one ``mpjax demo --quick``."""
    root = tmp_path_factory.mktemp("demo")
    out = root / "out"
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(root)  # nothing may appear here: the run checkpoints go under --out
        mp.setenv("COLUMNS", "80")  # what a pipe, CI or a default terminal gets
        import io
        from contextlib import redirect_stdout

        buffer = io.StringIO()
        with redirect_stdout(buffer):
            code = cli.main(["demo", "--quick", "--out", str(out)])
    return code, buffer.getvalue(), out, root


@pytest.mark.xdist_group("demo")
def test_demo_quick_covers_every_analytic_task_and_the_first_mjx_twin(demo):
    code, text, out, _ = demo
    assert code == 0, text
    rows = json.loads((out / "rollout_study.json").read_text())
    assert {r["task"] for r in rows} == set(DEMO_TASKS)
    hidden = [n for n in registry.names() if n not in DEMO_TASKS]
    assert f"not shown (MJX compiles are slow; run with --all-mjx): {', '.join(hidden)}" in " ".join(text.split())
    for r in rows:
        assert r["episodes"] == (4 if r["backend"] == "mjx" else 8)
        assert r["panel"] in study.PANEL_KINDS and r["nonfinite_count"] == 0
        assert np.isfinite(r["return_mean"]) and r["compile_s"] > 0 and r["run_s"] > 0
    # the zero and the random policy of a task share its one compilation
    by_task: dict[str, set] = {}
    for r in rows:
        by_task.setdefault(r["task"], set()).add(r["compile_s"])
    assert all(len(v) == 1 for v in by_task.values())
    # bandit-1d has no observation and one step: its panel plots the outcome, not obs[0]
    assert {r["panel"] for r in rows if r["task"] == "bandit-1d"} == {"outcome"}
    assert (out / "rollout_study.png").stat().st_size > 10_000


@pytest.mark.xdist_group("demo")
def test_demo_output_fits_80_columns_and_says_where_things_are(demo):
    _, text, out, _ = demo
    lines = text.rstrip("\n").splitlines()
    done = max(i for i, line in enumerate(lines) if line.startswith("done in "))
    tail = lines[done:]
    too_wide = [line for line in lines if len(line) > 80 and line not in tail]  # paths may be long
    assert not too_wide, too_wide
    assert "…" not in text  # nothing truncated
    # every task's row is printed with untruncated numbers
    for name in DEMO_TASKS:
        assert re.search(rf"^{re.escape(name)}\s+(zero|random)\s+-?[0-9]", text, re.M), name
    assert tail[0].startswith("done in ") and tail[1] == f"  summary: {out / 'summary.md'}"
    assert f"  report:  {out / 'pmp-via-point' / 'report.md'}" in tail
    assert f"  report:  {out / 'balance-push' / 'report.md'}" in tail
    assert f"  figure:  {out / 'rollout_study.png'}" in tail
    assert any(line.startswith(f"  figures: {out / 'pmp-via-point'}/*.png (fig8_3") for line in tail)
    summary = (out / "summary.md").read_text()
    assert summary.count("\n| ") >= len(DEMO_TASKS) + 1  # every row, plus the header
    assert "| non-finite |" in summary and "### pmp-via-point" in summary and "### balance-push" in summary


@pytest.mark.xdist_group("demo")
def test_demo_writes_the_pmp_via_point_report(demo):
    _, _, out, cwd = demo
    folder = out / "pmp-via-point"
    results = json.loads((folder / "results.json").read_text())
    assert results["quick"] is True
    ids = {c["id"] for c in results["claims"]}
    assert {"fig8.3-pmp-mean", "fig8.4-noise-speed", "table8.1-d1", "fig8.5-generalisation"} <= ids
    for c in results["claims"]:
        assert c["paper"] is not None and c["ours"] is not None
    for name in ("fig8_3", "fig8_4_noise", "fig8_4_no-noise", "fig8_5"):
        assert (folder / f"{name}.png").stat().st_size > 1000
    assert "PMP-CMA" in (folder / "report.md").read_text()
    assert any(p.is_dir() for p in out.glob("pmp-via-point-*"))  # checkpoints of the learning runs, under --out
    assert not (cwd / "runs").exists()  # and nothing in the working directory


@pytest.mark.xdist_group("demo")
def test_demo_writes_the_balance_push_report_contract(demo):
    _, _, out, _ = demo
    folder = out / "balance-push"
    results = json.loads((folder / "results.json").read_text())
    assert {"experiment", "quick", "device", "versions", "wall_time_s", "claims"} <= set(results)
    assert results["experiment"] == "balance-push" and results["quick"] is True
    assert len(results["claims"]) == 4
    for claim in results["claims"]:
        assert {"id", "description", "paper", "ours", "band", "pass"} <= set(claim)
        tol = max(0.15 * abs(claim["paper"]), 0.1e-2)
        assert claim["pass"] == (abs(claim["ours"] - claim["paper"]) <= tol)  # computed, not written
    assert (folder / "report.md").exists() and (folder / "push_response.png").stat().st_size > 1000
    assert (out / "README.md").exists()  # the index of the reproductions in the folder


# --- the figure and the table for every shape a task may have (no compilation) ----------


def _panel(kind, horizon=5, obs_dim=2, episodes=6):
    rng = np.random.default_rng(0)
    valid = np.ones((min(3, episodes), horizon), bool)
    valid[0, 3:] = False  # an episode that ended early
    return study.TaskPanel(
        kind=kind,
        times=np.arange(horizon) * 0.1,
        observations=rng.normal(size=(min(3, episodes), horizon, obs_dim)),
        valid=valid,
        first_actions=rng.uniform(size=episodes),
        returns=np.concatenate([rng.normal(size=episodes - 1), [-np.inf]]),  # one non-finite episode
    )


def test_plot_study_draws_every_panel_kind(tmp_path):
    panels = {
        "many-steps": _panel("trajectory"),
        "one-step-no-obs": _panel("outcome", horizon=1, obs_dim=0),
        "nothing-to-plot-against": _panel("returns", horizon=1, obs_dim=0),
    }
    path = study.plot_study(panels, tmp_path / "study.png")
    assert path.stat().st_size > 5000
    with pytest.raises(ValueError, match="kind 'bar'"):
        study.plot_study({"x": _panel("bar")}, tmp_path / "bad.png")
    with pytest.raises(ValueError, match="panels is empty"):
        study.plot_study({}, tmp_path / "none.png")


def test_panel_kind_follows_the_task_shape():
    class Spec:
        def __init__(self, obs_dim, horizon, action_dim):
            self.obs_dim, self.horizon, self.action_dim = obs_dim, horizon, action_dim

    class Fake:
        def __init__(self, *shape):
            self.spec = Spec(*shape)

    assert study.panel_kind(Fake(4, 100, 1)) == "trajectory"
    assert study.panel_kind(Fake(0, 1, 1)) == "outcome"  # a bandit
    assert study.panel_kind(Fake(3, 1, 2)) == "outcome"  # one decision
    assert study.panel_kind(Fake(0, 50, 1)) == "outcome"  # no observation to draw
    assert study.panel_kind(Fake(0, 1, 0)) == "returns"


@pytest.mark.parametrize(
    "value, text",
    [(-104000.0, "-1.04e5"), (0.92134, "0.921"), (31.0, "31"), (2.5e-7, "2.5e-7"), (float("nan"), "nan")],
)
def test_format_sig_is_three_significant_digits(value, text):
    assert study.format_sig(value) == text


def test_study_rejects_bad_arguments():
    with pytest.raises(ValueError, match="episodes=0"):
        study.rollout_study({}, episodes=0)
    with pytest.raises(ValueError, match="'clever'"):
        study.rollout_study({}, policy_names=("clever",))
    with pytest.raises(ValueError, match="columns"):
        study.table_cells([], ["nope"])
