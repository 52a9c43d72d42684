"""A small learner driven by the run loop, for the kill-and-resume test (run as a script)."""

from __future__ import annotations

import argparse
import sys
import time

import jax
import jax.numpy as jnp

from mpjax.host.runloop import add_run_arguments, options_from_args, run

CONFIG = {"population": 16, "dims": 5, "decay": 0.97}


@jax.jit
def learner_step(state, key):
    """(1, λ) evolution strategy on a sphere: a real stochastic learner state."""
    mean, sigma = state
    samples = mean[None, :] + sigma * jax.random.normal(key, (CONFIG["population"], CONFIG["dims"]))
    cost = (samples**2).sum(-1)
    best = samples[jnp.argmin(cost)]
    return (0.7 * mean + 0.3 * best, sigma * CONFIG["decay"]), {"cost": cost.min(), "env_steps": jnp.float32(16)}


def evaluate(state, key):
    mean, _ = state
    return {"mean_cost": (mean**2).sum()}


def initial_state():
    return (jnp.full((CONFIG["dims"],), 2.0), jnp.asarray(1.0))


def main(argv: list[str]) -> None:
    """``python -m tests.runloop_job --run-dir D --iterations N [--resume] [--eval-only] [--delay S]``."""
    parser = argparse.ArgumentParser()
    add_run_arguments(parser, iterations=40)
    parser.add_argument("--delay", type=float, default=0.0)
    args = parser.parse_args(argv)
    options = options_from_args(args, default_run_dir="runs/runloop-job")
    options.checkpoint_every = 5

    def step(state, key):  # optionally slow, so that the test can kill it mid-run
        time.sleep(args.delay)
        return learner_step(state, key)

    run(jax.random.PRNGKey(42), step, initial_state(), options, config=CONFIG, eval_fn=evaluate)


if __name__ == "__main__":
    main(sys.argv[1:])
