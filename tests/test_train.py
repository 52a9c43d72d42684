"""``mpjax train`` end to end, in-process (``cli.main``): train → checkpoint → resume → eval-only
for two representations × two methods, resume bit-identical to an uninterrupted run, the
TensorBoard events read back with ``tensorboard``'s EventAccumulator, bad configs, and a run
directory rendered by ``mpjax render`` (the episodes train's evaluation scores).

One tiny set-up for all of them (via-point, 10 steps, 2 trials × 6 samples, 2 generations per
compiled call); the compiled programs are kept per process (``tasks.experiments.train``), so
each combination compiles once however many runs it makes.
"""

from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from PIL import Image

from mpjax import cli
from mpjax.host import runloop
from tasks.experiments import train as tr
from tasks.experiments import train_runs

TINY = [
    "--task",
    "via-point",
    "--trials",
    "2",
    "--no-progress",
    "--set",
    "task_set.horizon=10",
    "--set",
    "task_set.via_time=0.05",
    "--set",
    "chunk=2",
    "--set",
    "popsize=6",
    "--set",
    "rollouts_per_sample=1",
    "--set",
    "output.eval_episodes=4",
]
COMBINATIONS = [("linear", "cmaes"), ("linear", "pi2"), ("dmp", "cmaes"), ("dmp", "pi2")]


def _train(run_dir, representation, method, generations, *extra):
    argv = ["train", "--representation", representation, "--method", method, "--generations", str(generations)]
    return cli.main([*argv, *TINY, "--run-dir", str(run_dir), *extra])


def _lines(path):
    return path.read_text().splitlines()


def _state(run_dir, representation, method):
    """The latest checkpoint's carries, restored against the compiled set-up's initial carries."""
    config = tr.resolve({}, {**_overrides(), "representation": representation, "method": method})
    compiled = tr.compile_setup(config)
    ckpt = runloop.Checkpointer(run_dir / "checkpoints")
    try:
        state, key, iteration, _ = ckpt.restore(compiled.carries0, jax.random.PRNGKey(0))
    finally:
        ckpt.close()
    return state, key, iteration


def _overrides():
    pairs = [TINY[i + 1] for i in range(len(TINY) - 1) if TINY[i] == "--set"]
    out = {k: json.loads(v) for k, _, v in (p.partition("=") for p in pairs)}
    return {**out, "task": "via-point", "trials": 2}


@pytest.mark.parametrize(("representation", "method"), COMBINATIONS)
def test_train_resume_eval_only(tmp_path, capsys, representation, method):
    whole, split = tmp_path / "whole", tmp_path / "split"
    assert _train(whole, representation, method, 4) == 0
    assert _train(split, representation, method, 2) == 0  # an interrupted run: 1 of 2 iterations
    assert len(_lines(split / "metrics.jsonl")) == 1
    assert _train(split, representation, method, 4, "--resume") == 0
    # the resumed run equals the uninterrupted one bit for bit: its log, its state, its evaluation
    assert _lines(split / "metrics.jsonl") == _lines(whole / "metrics.jsonl")
    a, b = _state(whole, representation, method), _state(split, representation, method)
    assert a[2] == b[2] == 2
    for x, y in zip(jax.tree.leaves(a[:2]), jax.tree.leaves(b[:2]), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    trained = json.loads((split / "eval.json").read_text())
    assert trained == json.loads((whole / "eval.json").read_text())
    assert len(trained["best_cost"]) == 2 and np.all(np.isfinite(trained["best_cost"]))
    assert (split / "learning_curve.png").stat().st_size > 0
    resolved = json.loads((split / "config.json").read_text())
    assert resolved["representation"] == representation and resolved["task_set"]["horizon"] == 10
    # eval-only rolls out the checkpoint's best policies again: the same costs, printed and saved
    (split / "eval.json").unlink()
    capsys.readouterr()
    assert _train(split, representation, method, 4, "--eval-only", "--set", "output.eval_episodes=4") == 0
    out = capsys.readouterr().out
    assert json.loads((split / "eval.json").read_text()) == trained
    assert f"{trained['best_cost'][0]:.6g}" in out and "output.eval_episodes = 4" in out


def test_tensorboard_events_read_back(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    run_dir = tmp_path / "run"
    assert _train(run_dir, "linear", "cmaes", 2) == 0
    assert _train(run_dir, "linear", "cmaes", 4, "--resume") == 0  # a second event file, appended
    acc = EventAccumulator(str(run_dir / "tensorboard"))
    acc.Reload()
    tags = acc.Tags()["scalars"]
    assert {"cost", "cost_mean", "best_f/mean", "best_f/min"} <= set(tags)
    records = [json.loads(line) for line in _lines(run_dir / "metrics.jsonl")]
    events = acc.Scalars("cost")
    assert [e.step for e in events] == [r["iteration"] for r in records] == [0, 1]
    np.testing.assert_allclose([e.value for e in events], [r["cost"] for r in records], rtol=1e-6)


def test_config_file_and_overrides(tmp_path):
    toml = tmp_path / "run.toml"
    toml.write_text('representation = "linear"\nmethod = "cem"\ntrials = 3\n[linear]\ngain_bound = 5.0\n')
    config = tr.resolve(tr.load_file(toml), {"trials": 2, "linear.offset_bound": 2})
    assert (config.method, config.trials, config.linear.gain_bound, config.linear.offset_bound) == ("cem", 2, 5.0, 2.0)
    # the per-task defaults: the thesis' via-point DMP (σ₀ 0.05, 20 rollouts per evaluation)
    assert (tr.default_config("via-point", "dmp").exploration_rate, tr.default_config().rollouts_per_sample) == (
        0.05,
        20,
    )


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--set", "bogus=1"], "unknown config key 'bogus'"),
        (["--set", "dmp.bogus=1"], "unknown config key 'dmp.bogus'"),
        (["--set", "trials=0"], "trials"),
        (["--set", "chunk=abc"], "chunk='abc'"),
        (["--set", "dmp=3"], "dmp=3: is a section"),
        (["--set", "output.tensorboard=1"], "allowed are true and false"),
        (["--representation", "pmp", "--task", "pendulum-swingup"], "combinations: linear: every task"),
        (["--representation", "pmp", "--method", "pi2"], "step-based"),
        (["--method", "nope"], "nope"),
        (["--task", "nope"], "nope"),
        (["--config", "missing.yaml"], "allowed are .json and .toml"),
    ],
)
def test_bad_config_exits_2_with_one_line(argv, needle, capsys):
    assert cli.main(["train", *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("mpjax train: error:") and err.count("\n") == 1 and needle in err


def test_bad_config_file_and_eval_only_without_run(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("trials = [\n")
    assert cli.main(["train", "--config", str(bad)]) == 2
    assert "not valid TOML" in capsys.readouterr().err
    assert cli.main(["train", "--eval-only", "--run-dir", str(tmp_path / "empty")]) == 2
    assert "no checkpoint" in capsys.readouterr().err


def _script(name):
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "scripts" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize(
    ("name", "extra"),
    [
        ("train_dmp_via_point", []),
        ("train_pi2_dmp", []),
        ("train_pmp_balance", ["--task", "via-point"]),
        ("train_cgb_bandit", []),
    ],
)
def test_train_scripts_quick(tmp_path, capsys, name, extra):
    # the via-point scripts' quick runs are the tests' tiny set-up: their programs are compiled already
    assert _script(name).main(["--quick", "--run-dir", str(tmp_path), *extra]) == 0
    assert "outputs in" in capsys.readouterr().out
    evaluation = json.loads((tmp_path / "eval.json").read_text())
    costs = evaluation.get("best_cost", evaluation.get("regret"))
    assert len(costs) > 0 and np.all(np.isfinite(costs))
    assert len(_lines(tmp_path / "metrics.jsonl")) == 2 and (tmp_path / "learning_curve.png").exists()


# ---------------------------------------------------------------------------------------------
# mpjax render of a run directory (after the tests above: their compiled programs are reused)


@pytest.fixture(scope="module")
def render_runs(tmp_path_factory):
    """One tiny run (1 iteration) per representation, CMA-ES: the set-ups compiled above."""
    runs = {}
    for representation in ("linear", "dmp"):
        runs[representation] = tmp_path_factory.mktemp(representation)
        assert _train(runs[representation], representation, "cmaes", 2) == 0
    return runs


@pytest.mark.parametrize("representation", ["linear", "dmp"])
def test_render_shows_the_trained_policy(render_runs, tmp_path, capsys, representation):
    run_dir = render_runs[representation]
    state, _, iteration = _state(run_dir, representation, "cmaes")
    trial = int(np.argmin(np.asarray(state.best_f)))
    run = train_runs.load_run(run_dir)
    assert (run.task, run.representation, run.source, run.trial, run.iteration) == (
        "via-point",
        representation,
        "best_x",
        trial,
        iteration,
    )
    assert run.config == tr.resolve(json.loads((run_dir / "config.json").read_text()))
    assert run.overrides == {"horizon": 10, "via_time": 0.05}
    np.testing.assert_array_equal(run.theta, np.asarray(state.best_x)[trial])
    assert train_runs.load_run(run_dir, trial=1 - trial).trial == 1 - trial
    out = tmp_path / "run.png"
    capsys.readouterr()
    assert cli.main(["render", "via-point", "--policy", str(run_dir), "--episodes", "3", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert f"best_x of trial {trial} at iteration {iteration}" in printed and f"wrote {out}" in printed
    # the episodes shown are those train's own evaluation scores: −(mean return) is its cost of θ
    rec = train_runs.record_run(run.config, run.theta, episodes=3, seed=0)  # the command's compiled rollout
    assert f"mean return {rec.returns.mean():.4g}" in printed
    problem = tr.compile_setup(run.config).problem
    cost = jax.jit(problem.make_fitness(3))(jax.random.PRNGKey(0), jnp.asarray(run.theta)[None])
    np.testing.assert_allclose(-rec.returns.mean(), float(cost[0]), rtol=1e-5)
    with Image.open(out) as img:  # a point mass: its states and actions over time
        rgb = np.asarray(img.convert("RGB"), np.int16)
    assert rgb.shape == (560, 800, 3) and (np.ptp(rgb, axis=-1) > 80).sum() > 2000


def test_render_run_directory_errors(render_runs, tmp_path, capsys):
    run_dir = render_runs["linear"]
    with pytest.raises(ValueError, match="not 'acrobot-swingup'"):
        train_runs.resolve_policy(str(run_dir), "acrobot-swingup")
    with pytest.raises(ValueError, match=r"trial=5: allowed is 0..1"):
        train_runs.load_run(run_dir, trial=5)
    bad = tmp_path / "bad"
    bad.mkdir()
    cases = [
        ({"task": "via-point", "representation": "dmp-magic"}, "representation='dmp-magic'; render shows runs of"),
        ({"task": "via-point", "experiment": "mt-rl"}, "representation=None"),  # a reproduction's run directory
        ({"task": "pendulum-swingup", "representation": "dmp"}, "not a valid mpjax train config: representation="),
        ({"task": "via-point", "representation": "linear"}, "no checkpoint"),
    ]
    for config, needle in cases:
        (bad / "config.json").write_text(json.dumps(config))
        assert cli.main(["render", "via-point", "--policy", str(bad)]) == 2
        err = capsys.readouterr().err
        assert err.startswith("mpjax render: error:") and err.count("\n") == 1 and needle in err, err
