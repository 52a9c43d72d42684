"""Shared test setup: strict numerics, CPU, small shared fixtures, the grouping of tests for
pytest-xdist.

``make test`` runs the suite on two workers (``pytest -n 2 --dist loadgroup``; CI has 2 cores and
the suite is compile-bound: XLA compiles a program on one core). Each test module is one group, so
a module's fixtures are built once, on one worker; tests of several modules that share compiled
programs name a common group (``@pytest.mark.xdist_group("demo")``: the demo and the tests that
reuse the demo's compiled rollouts). Groups are handed out longest first (:data:`LONG_GROUPS`) so
that no long group starts last and leaves a core idle. Without ``-n`` the suite runs as before.
"""

from __future__ import annotations

import contextlib
import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")
# The suite is compile-bound (thousands of small programs, run once each), so two XLA:CPU
# settings that trade the programs' speed for compile time are set for it:
#
# * the LLVM backend at -O0: ~20 % faster compiles (measured: tests/grasping/test_cgb.py 106 s ->
#   88 s; the whole suite on 2 cores 19.6 -> 15.8 min);
# * XLA:CPU's older loop emitters instead of its MLIR fusion emitters
#   (``--xla_cpu_use_fusion_emitters=false``): about half the compile time again (measured on one
#   core, jax 0.10.2: tests/planning/test_dmp_baseline.py 50.6 -> 23.9 s, test_online.py +
#   test_cmaes.py 83.4 -> 40.9 s; a fresh clone's ``make test`` on 2 cores 23:37 -> 10:42, the
#   Makefile). Added only where this jaxlib knows the flag: XLA aborts on an unknown one.
#
# The HLO passes are XLA's usual ones; the machine code is not optimised, so float results may
# differ from the default build in the last bits (e.g. no FMA contraction) and two *different*
# programs that agree bit for bit at -O2 may not here: tests compare different programs with a
# tolerance, runs of one program bit for bit. Reproductions and benchmarks run with the default
# flags. Set before jax initialises its backend; subprocess tests inherit them.
FAST_COMPILE_FLAGS = ("--xla_backend_optimization_level=0", "--xla_cpu_use_fusion_emitters=false")


def _jaxlib_knows(flag: str) -> bool:
    """Whether the installed jaxlib's XLA defines ``flag`` (its name is in the shared library)."""
    import importlib.util
    import mmap
    import pathlib

    spec = importlib.util.find_spec("jaxlib")
    if spec is None or spec.origin is None:
        return False
    name = flag.lstrip("-").split("=")[0].encode()
    for lib in sorted(pathlib.Path(spec.origin).parent.glob("*.so"), key=lambda p: -p.stat().st_size):
        with open(lib, "rb") as f, mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as m:
            if m.find(name) >= 0:
                return True
    return False


def with_fusion_emitters(flags: str) -> str:
    """``flags`` without the loop-emitter setting: XLA:CPU's default emitters, as users run.

    For the subprocess tests that compare two *differently partitioned* programs of a chaotic
    learner (1 vs 4 devices, 1 vs 2 processes): with the default emitters the partitions round
    alike (measured: agreement within float32 rounding), with the loop emitters a batch of 2
    and one of 4 round differently and a PMP learning run's best cost after 2 generations
    differs by up to 50 % (tests/test_distributed_trials.py, measured on jax 0.10.2)."""
    return " ".join(f for f in flags.split() if not f.startswith("--xla_cpu_use_fusion_emitters"))


for _flag in FAST_COMPILE_FLAGS:
    _name = _flag.lstrip("-").split("=")[0]
    if _name not in os.environ.get("XLA_FLAGS", "") and (_flag == FAST_COMPILE_FLAGS[0] or _jaxlib_knows(_flag)):
        os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {_flag}".strip()

import jax  # noqa: E402  (after XLA_FLAGS are set)
import pytest  # noqa: E402

jax.config.update("jax_numpy_rank_promotion", "raise")

# the longest groups, longest first (measured: ``pytest --durations``); handed out before the rest
LONG_GROUPS = (
    "demo",
    "tests/value/test_mt_fqi.py",
    "tests/value/test_reproduce_mt_rl.py",
    "mjx-grasp",
    "hoap2",
    "asg",
    "tests/value/test_reproduce_lawer.py",  # its MJX smoke run compiles the twin's programs (≈ 1–2 min)
)


@contextlib.contextmanager
def float64():
    """64-bit JAX inside the block (reference tests only)."""
    enable = getattr(jax, "enable_x64", None)
    if enable is None:  # older/newer jax without the top-level context manager
        from jax.experimental import enable_x64 as enable
    with enable(True):
        yield


@pytest.fixture
def x64():
    with float64():
        yield


@pytest.fixture(autouse=True, scope="module")
def _release_compiled_programs():
    """Drop JAX's compiled programs after each test module.

    The suite compiles thousands of programs in one process (eager jnp calls included), and
    XLA:CPU keeps each one's code mapped: about 6 memory mappings per program (measured), so
    a whole suite approaches Linux's default vm.max_map_count of 65530, past which the next
    compile dies with a segfault (it did, twice, in test_lawer's float64 fixture near the
    suite's end). ``jax.clear_caches()`` releases them. Test modules share few jitted programs
    (the demo study's compiled rollouts, shared by test_demo and test_tasks, are held by
    mpjax.host.study and survive the clearing), so this costs little recompilation.
    """
    yield
    jax.clear_caches()


def _group(item: pytest.Item) -> str:
    mark = item.get_closest_marker("xdist_group")
    if mark is not None:
        return str(mark.args[0] if mark.args else mark.kwargs["name"])
    return item.nodeid.split("::", 1)[0]


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """One xdist group per module unless a test names one; long groups first (stable otherwise)."""
    rank = {name: i for i, name in enumerate(LONG_GROUPS)}
    for item in items:
        if item.get_closest_marker("xdist_group") is None:
            item.add_marker(pytest.mark.xdist_group(_group(item)))
    items.sort(key=lambda item: rank.get(_group(item), len(rank)))
