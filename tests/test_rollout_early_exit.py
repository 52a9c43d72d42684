"""The rollout engine's early exit (mpjax/rollout.py, module docstring "Early exit").

The early-exit loop (a while loop over chunks of steps that stops once the whole batch has
ended) must return the very Trajectory of the plain scan over the horizon, bit for bit: for a
falling task and one whose episodes run to the horizon, with summary and full records, with
a stateful policy whose ``stop`` ends episodes, and without recompiling on a second call.
Small batches and horizons; T = 31 with ``chunk_steps=4`` gives 8 chunks of 4, the last one
running past T (the masked overrun).
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mpjax import policies
from mpjax import rollout as ro
from tasks import registry

T, CHUNK = 31, 4


def assert_bitwise_equal(a, b):
    assert jax.tree.structure(a) == jax.tree.structure(b)
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        x, y = np.asarray(x), np.asarray(y)
        assert x.dtype == y.dtype and x.shape == y.shape
        assert x.tobytes() == y.tobytes(), (x, y)


@dataclasses.dataclass(frozen=True)
class Countdown:
    """a = g·o₁ + ε with ε ~ N(0, 1) recorded, ending its episode itself after ``budget`` steps
    (``stop`` before the step): a stateful policy whose actions after the end still vary with t."""

    def init(self, key, params, obs):
        del key, obs
        return {"left": params["budget"]}

    def act(self, params, policy_state, obs, t, key):
        eps = jax.random.normal(key, (1,))
        return params["gain"] * obs[:1] + eps, {"left": policy_state["left"] - 1}, {"noise": eps}

    def stop(self, params, policy_state):
        return policy_state["left"] < 0


@pytest.mark.parametrize("record", ["summary", "full"])
def test_falling_task_exits_early_with_the_same_trajectory(record):
    # Euler with one substep: the same fall as the seed's RK4 at two thirds of its compile time
    task = registry.make("balance-4link", horizon=T, integrator="euler", substeps=1)
    params = policies.uniform_params(task)
    keys = ro.episode_keys(jax.random.PRNGKey(0), 6)
    run = lambda early_exit: ro.rollout_batch(  # noqa: E731
        keys, task, policies.uniform_random, params, record=record, mesh=None, early_exit=early_exit, chunk_steps=CHUNK
    )
    fast, full_horizon = run(True), run(False)
    assert_bitwise_equal(fast, full_horizon)
    assert bool(fast.terminated.all()) and int(fast.length.max()) < T - CHUNK  # a chunk or more was skipped
    if record == "full":  # the skipped steps' records: frozen state, reward 0, done, the policy's actions
        assert fast.actions.shape == (6, T, 4) and bool(fast.dones[:, -1].all())
        assert len(np.unique(np.asarray(fast.actions[:, -1]))) > 1


@pytest.mark.parametrize("record", ["summary", "full"])
def test_stateful_policy_with_stop_and_no_recompile(record):
    task = registry.make("pendulum-swingup", horizon=T)
    policy, spec = Countdown(), {"budget": True, "gain": False}
    runs_on = {"budget": jnp.array([3, 40, 7, 12]), "gain": jnp.float32(-0.5)}  # one runs to the horizon
    stops = {"budget": jnp.array([3, 5, 7, 12]), "gain": jnp.float32(-0.5)}  # all end by t = 12
    keys = ro.episode_keys(jax.random.PRNGKey(1), 4)

    def run(params, early_exit):
        return ro.rollout_batch(
            keys, task, policy, params, params_batched=spec, record=record, mesh=None, early_exit=early_exit,
            chunk_steps=CHUNK,
        )  # fmt: skip

    for params in (runs_on, stops):
        fast = run(params, True)
        assert_bitwise_equal(fast, run(params, False))
        np.testing.assert_array_equal(fast.length, np.minimum(params["budget"], T))
        np.testing.assert_array_equal(fast.policy_state["left"], np.maximum(params["budget"] - T, 0))
        if params is runs_on:
            size = ro._rollout_many._cache_size()
    assert ro._rollout_many._cache_size() == size  # new parameters: no new program
    if record == "full":  # a single episode runs the same loop
        one = lambda early_exit: ro.rollout(  # noqa: E731
            keys[3], task, policy, jax.tree.map(lambda x: x[-1] if x.ndim else x, stops), record=record,
            early_exit=early_exit, chunk_steps=CHUNK,
        )  # fmt: skip
        assert_bitwise_equal(one(True), one(False))


@dataclasses.dataclass(frozen=True)
class Observer:
    def init(self, key, params, obs):
        return jnp.zeros(())

    def act(self, params, policy_state, obs, t, key):
        return jnp.zeros(1), policy_state, {}

    def observe(self, params, policy_state, transition):
        return policy_state + 1.0


def test_chunk_length_and_when_the_scan_runs():
    random = policies.uniform_random
    assert ro.check_early_exit(random, True, 16, 500) == 10  # the largest divisor of T in [C/2, C]
    assert ro.check_early_exit(random, True, 16, 400) == 16
    assert ro.check_early_exit(random, True, CHUNK, T) == 4  # no divisor: 8 chunks of 4 cover 32 ≥ 31 steps
    assert ro.check_early_exit(random, True, 16, 101) == 15  # 7 chunks of 15: 4 steps past T
    assert ro.check_early_exit(random, True, ro.CHUNK_STEPS, 500) == 10
    assert ro.check_early_exit(random, False, 16, 500) is None
    assert ro.check_early_exit(random, True, 16, 16) is None  # one chunk: nothing to skip
    assert ro.check_early_exit(Observer(), True, 16, 500) is None  # observe sees every step
    with pytest.raises(ValueError, match="early_exit='yes' must be a bool"):
        ro.check_early_exit(random, "yes", 16, 500)
    for bad in (0, True, 2.0):
        with pytest.raises(ValueError, match=f"chunk_steps={bad!r} must be an integer >= 1"):
            ro.check_early_exit(random, True, bad, 500)
    with pytest.raises(ValueError, match="chunk_steps=0"):
        ro.rollout(jax.random.PRNGKey(0), registry.make("pendulum-swingup"), policies.constant, jnp.zeros(1),
                   chunk_steps=0)  # fmt: skip
