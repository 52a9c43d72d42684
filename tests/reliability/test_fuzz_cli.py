"""Fuzz every ``mpjax`` subcommand with hostile arguments (issue 26, item 1).

Each case runs ``mpjax.cli.main`` in-process in a fresh working folder; the contract it checks
(:func:`tests.reliability.cli_cases.check`): exit 0 or 2, a one-line error naming the hostile
argument, no other exception, no write outside ``--out``. Long work is stubbed
(:func:`~tests.reliability.cli_cases.stubbed_work`); rollouts run for real at 1–3 episodes of a
few steps. ``scripts/fuzz.py`` runs the same strategies with many more examples.
"""

from __future__ import annotations

import itertools

import pytest
from hypothesis import given

from tests.reliability import cli_cases
from tests.reliability.fuzz_settings import suite_settings

pytestmark = pytest.mark.reliability

# examples per subcommand (measured: the file takes ~8 s on one core, most of it the rollouts'
# compiles; scripts/fuzz.py runs thousands)
EXAMPLES = {
    "cli.argparse": 30,
    "cli.tasks": 60,
    "cli.rollout": 60,
    "cli.reproduce": 60,
    "cli.bench": 60,
    "cli.demo": 40,
    "cli.render": 60,
}


@pytest.fixture(scope="module")
def stubbed():
    with cli_cases.stubbed_work() as names:
        yield names


@pytest.mark.parametrize("target", sorted(EXAMPLES))
def test_fuzz_cli(target, stubbed, tmp_path_factory):
    strategy = cli_cases.targets(stubbed)[target]
    root = tmp_path_factory.mktemp(target.replace(".", "-"))
    counter = itertools.count()

    @suite_settings(EXAMPLES[target])
    @given(strategy)
    def probe(case):
        cli_cases.check(case, root / f"case{next(counter)}")

    probe()


def test_reproduce_checkpoints_land_under_out(stubbed, tmp_path):
    """The issue's report: ``reproduce pmp-via-point --out DIR`` put its run checkpoints under
    ./runs/reproduce of the working folder. The stub experiment writes its checkpoint where a real
    one does (``RunsPath``); it must appear under DIR, and nothing in the working folder."""
    case = cli_cases.Case(("reproduce", "pmp-via-point", "--quick", "--out", "../elsewhere"), (), ("../elsewhere",))
    cli_cases.check(case, tmp_path)
    assert (tmp_path / "elsewhere" / "pmp-via-point" / "stub" / "checkpoint.json").is_file()
    assert (tmp_path / "elsewhere" / "pmp-via-point" / "results.json").is_file()
    assert not (tmp_path / "cwd" / "runs").exists()


@pytest.mark.parametrize(
    "argv, message",
    [
        (("rollout", "pendulum-swingup", "--episodes", "4", "--set", "dt=nan"), "dt=nan must be"),
        (("rollout", "pendulum-swingup", "--episodes", "4", "--set", "c2=nan"), "c2=nan must be finite"),
        (("rollout", "pendulum-swingup", "--episodes", "4", "--set", "c2=1e400"), "c2=inf must be finite"),
        (("reproduce", "cgb-bandit", "--quick", "--out", "/proc/forbidden"), "--out='/proc/forbidden': cannot create"),
        (("rollout", "pendulum-swingup", "--batch-size", "0"), "--batch-size=0 must be an integer ≥ 1"),
        (("rollout", "pendulum-swingup", "--seed", "4294967296"), "--seed=4294967296 must be an integer in [0, "),
        (("demo", "--episodes", "0", "--out", "d"), "--episodes=0 must be an integer ≥ 1"),
        (("reproduce", "cgb-bandit", "--trials", "0"), "--trials=0 must be an integer ≥ 1"),
    ],
)
def test_issue_defects_exit_2_with_one_line(stubbed, tmp_path, argv, message):
    """The defects the issue lists (and those the fuzzer found), each as the one-line error now given."""
    import contextlib
    import io

    err = io.StringIO()
    with cli_cases.workdir(tmp_path), contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = cli_cases.cli.main(list(argv))
    assert code == 2 and message in err.getvalue() and len(err.getvalue().strip().splitlines()) == 1, err.getvalue()
