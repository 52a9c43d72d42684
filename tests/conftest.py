"""Shared test setup: strict numerics, CPU, small shared fixtures."""

from __future__ import annotations

import contextlib
import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import jax
import pytest

jax.config.update("jax_numpy_rank_promotion", "raise")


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
