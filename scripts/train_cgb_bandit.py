"""Continuum Gaussian Bandits on the 1-D bandit task (Kroemer et al. 2010, §4.1), as a training run.

CGB is not a policy search over a parameter vector: it is a bandit that keeps a GP over the
actions it tried and picks the next one by ascending the merit μ + σ (``mpjax.grasping.cgb``;
its ``ask(key, config, params, state)`` / ``tell(config, params, state, action, reward)`` do not
fit the ``mpjax.search`` protocol, whose methods ask for a whole population at once and learn
from its costs). So this script drives CGB directly — but through the same run loop as
``mpjax train`` (``mpjax.host.runloop``): one iteration is ``chunk`` CGB decisions (a
``lax.scan``) on each of R random reward functions of task ``bandit-1d`` (``jax.vmap`` over
them), one compiled call; the progress bar shows the live regret, and the run writes
``metrics.jsonl``, TensorBoard events, checkpoints of the R GP states (``--resume``) and
``eval.json`` (each function's final greedy arm and its expected reward).

Cost = regret of a decision: the best expected reward reachable given the noise (0.9875, the
dashed line of the paper's Fig. 8) minus the expected reward of the arm pulled. CGB starts from
4 equispaced arms (the paper's initialisation), then decides.

Usage: python scripts/train_cgb_bandit.py [--quick] [--functions R] [--decisions N] [--run-dir DIR] [--resume]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from mpjax.grasping import cgb
from mpjax.host import runloop
from mpjax.host.train import plot_curve
from tasks import bandit_1d

N_INIT = 4  # equispaced initial arms (Kroemer et al. 2010, §4.1)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="smoke run: 3 functions, 8 decisions")
    parser.add_argument("--functions", type=int, default=20, help="R random reward functions (the trials)")
    parser.add_argument("--decisions", type=int, default=51, help="CGB decisions after the initial arms")
    parser.add_argument("--chunk", type=int, default=10, help="decisions per compiled call")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--run-dir", default="runs/train/cgb-bandit")
    parser.add_argument("--resume", action="store_true")
    args = parser.parse_args(argv)
    if args.quick:
        args.functions, args.decisions, args.chunk = 3, 8, 4
    run_dir = Path(args.run_dir)

    task_config = bandit_1d.default_config()
    key_fns, key_init, key_run = jax.random.split(jax.random.PRNGKey(args.seed), 3)
    fns = bandit_1d.sample_functions(key_fns, args.functions, task_config)
    best_reward = bandit_1d.max_expected_reward()
    config = cgb.Config(n_dims=1, capacity=N_INIT + args.decisions)
    params = cgb.default_params(config, 0.0, 1.0, noise_var=bandit_1d.NOISE_WIDTH**2)
    x0 = jnp.linspace(0.0, 1.0, N_INIT)[:, None]

    def init_one(fn, key):  # the GP after the initial arms
        return cgb.init(config, params, x0, bandit_1d.observe(key, task_config, fn, x0[:, 0]))

    states0 = jax.vmap(init_one)(fns, jax.random.split(key_init, args.functions))

    def decide(fn, state, key):  # one CGB decision on one function
        k_ask, k_pull = jax.random.split(key)
        action, info = cgb.ask(k_ask, config, params, state)
        reward = bandit_1d.observe(k_pull, task_config, fn, action[0])
        regret = best_reward - bandit_1d.expected_reward(task_config, fn, action[0])
        return cgb.tell(config, params, state, action, reward), (regret, info["exploitation"])

    def step(states, key):  # `chunk` decisions on every function: one compiled call
        def body(s, k):
            s, (regret, exploitation) = jax.vmap(decide)(fns, s, jax.random.split(k, args.functions))
            return s, (regret, exploitation)

        states, (regret, exploitation) = jax.lax.scan(body, states, jax.random.split(key, args.chunk))
        metrics = {
            "best_f": regret.reshape(-1),  # (chunk · R,) the curve plot_curve draws
            "mean_f": regret.reshape(-1),
            "episodes": jnp.arange(1, args.chunk + 1, dtype=jnp.float32),  # decisions within the chunk
            "cost": jnp.min(regret[-1]),
            "cost_mean": jnp.mean(regret[-1]),
            "exploitation": jnp.mean(exploitation[-1]),
        }
        return states, metrics

    def evaluate(states, key):  # each function's greedy arm: the best local maximum of the GP mean
        actions = jax.vmap(lambda s: cgb.ask(key, config, params.replace(exploration=0.0), s)[0][0])(states)
        expected = jax.vmap(lambda fn, x: bandit_1d.expected_reward(task_config, fn, x))(fns, actions)
        return {"greedy_arm": actions, "expected_reward": expected, "regret": best_reward - expected}

    run_config = {"functions": args.functions, "decisions": args.decisions, "chunk": args.chunk, "seed": args.seed}
    options = runloop.RunOptions(
        run_dir=run_dir,
        iterations=-(-args.decisions // args.chunk),
        checkpoint_every=1,
        resume=args.resume,
        progress=not args.quick,
        cost_key="cost",
        mean_key="cost_mean",
        steps_key=None,
        tensorboard=True,
    )
    result = runloop.run(key_run, jax.jit(step), states0, options, config=run_config, eval_fn=jax.jit(evaluate))
    history = [  # the curve against decisions, not the chunk-local index
        {**r, "episodes": [N_INIT + r["iteration"] * args.chunk + e for e in r["episodes"]]} for r in result.history
    ]
    plot_curve(history, args.functions, run_dir / "learning_curve.png", "CGB on bandit-1d: regret of each decision")
    ev = result.eval_metrics or {}
    print(
        f"CGB on {args.functions} bandit-1d functions, {N_INIT} initial arms + "
        f"{result.iteration * args.chunk} decisions"
    )
    print(
        f"greedy arms' mean regret: {np.mean(ev['regret']):.4f} (expected rewards {json.dumps(ev['expected_reward'])})"
    )
    print(f"outputs in {run_dir}/ (metrics.jsonl, learning_curve.png, eval.json, tensorboard/)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
