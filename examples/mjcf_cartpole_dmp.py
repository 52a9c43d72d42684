"""An external MJCF as an mpjax task: swing up a dm_control-style cart-pole with a DMP tuned by CMA-ES.

    python examples/mjcf_cartpole_dmp.py            # ~1 min on a 2-core CPU
    python examples/mjcf_cartpole_dmp.py --quick    # the test's seconds-long form

What it shows: any MuJoCo model becomes a task with :func:`mpjax.sim.make_mjx_task` and a
subclass of :class:`mpjax.sim.MjxTask` that says what is rewarded (here the dm_control
swing-up's "upright and centred, gently"); a movement primitive then drives it through the
ordinary rollout engine, and one CMA-ES generation (sample λ DMPs, roll out all λ episodes in
one batch, update) is one compiled call.

Model: ``tasks/assets/cartpole.xml`` (a cart on a rail, a 1 m pole; qpos = [x, θ], θ = 0 up),
started hanging down (θ = π). Policy: a 1-D DMP (Schaal form, K basis functions, start and goal
at the rail's centre) gives the cart's desired position y(t), ẏ(t); a PD law tracks it,
u = k_p (y − x) + k_d (ẏ − ẋ), clipped to the motor's ctrlrange. CMA-ES searches the K forcing
weights w = s·θ (s scales the unit search box to the forcing's magnitude). Reward per step:
r = (1 + cos θ)/2 − 0.1 x² − 0.01 u² (the episode's return is maximised).

Writes a figure of the learning curve, the learned cart trajectory with the pole angle, and
stick figures of the cart-pole along the episode.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from functools import partial
from pathlib import Path

import _gallery
import jax
import jax.numpy as jnp
import numpy as np

from mpjax import rollout as ro
from mpjax import sim
from mpjax._struct import pytree_dataclass
from mpjax.primitives import dmp
from mpjax.search import base, cmaes

ASSET = Path(__file__).resolve().parents[1] / "tasks" / "assets" / "cartpole.xml"
NAME = "mjcf_cartpole_dmp"
KP, KD, WEIGHT_SCALE = 2.0, 0.5, 300.0


@pytree_dataclass
class CartpoleSwingup(sim.MjxTask):
    """Swing-up on the cart-pole MJCF: start hanging (θ = π) at rest, reward upright and centred."""

    def initial(self, key):
        qpos = jnp.asarray([0.0, jnp.pi], self.dtype)
        return qpos, jnp.zeros((self.model.nv,), self.dtype), jnp.zeros((0,), self.dtype)

    def outcome(self, state, u, next_state):
        x, theta = next_state.data.qpos[0], next_state.data.qpos[1]
        reward = 0.5 * (1.0 + jnp.cos(theta)) - 0.1 * x**2 - 0.01 * jnp.sum(u**2)
        return reward, jnp.zeros((), bool)


def make_task(horizon: int) -> CartpoleSwingup:
    # frame_skip 2: control at 50 Hz over MuJoCo's 100 Hz physics
    return sim.make_mjx_task(ASSET, name="cartpole-swingup", horizon=horizon, frame_skip=2, cls=CartpoleSwingup)


def track(params, obs, t, key):
    """PD tracking of the DMP's desired cart position; ``params = (y (T+1,), ẏ (T+1,))``."""
    y, yd = params
    x, xd = obs[0], obs[2]  # obs = [qpos (x, θ), qvel (ẋ, θ̇)]
    return jnp.atleast_1d(KP * (y[t] - x) + KD * (yd[t] - xd))


def dmp_setup(task: CartpoleSwingup, n_basis: int) -> tuple[dmp.Config, dmp.Params]:
    horizon = task.spec.horizon
    config = dmp.SCHAAL.config(1, n_basis=n_basis, dt=task.dt, n_steps=horizon, solver="linear")
    template = dmp.make_params(config, jnp.zeros((1, n_basis)), y0=0.0, goal=0.0, tau=horizon * task.dt)
    return config, template


@partial(jax.jit, static_argnums=0)  # one program, not hundreds of op-by-op dispatches outside the generation
def desired(config: dmp.Config, template: dmp.Params, theta: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(y, ẏ), each (T+1,), of one search vector θ (K,)."""
    traj = dmp.rollout(config, dataclasses.replace(template, weights=WEIGHT_SCALE * theta[None, :]))
    return traj.y[:, 0], traj.yd[:, 0]


def train(horizon: int, n_basis: int, popsize: int, generations: int, seed: int = 0):
    task = make_task(horizon)
    config, template = dmp_setup(task, n_basis)
    cma = cmaes.Config(n=n_basis, popsize=popsize)
    params = cmaes.default_params(cma, sigma0=0.3)

    def evaluate(key, thetas):  # (λ, K) -> returns (λ,) and aux (states (λ, T, 4), returns): λ MJX episodes
        population = jax.vmap(lambda th: desired(config, template, th))(thetas)
        keys = ro.episode_keys(key, thetas.shape[0])
        # no episode terminates early here, so the early exit's all-done check would only add a
        # second copy of the MJX step to compile (~7 s on the 2-core CPU)
        traj = ro.rollout_batch(keys, task, track, population, params_batched=True, early_exit=False)
        return traj.episode_return, (traj.states.x, traj.episode_return)

    def generation(carry, key):
        return base.generation(key, cmaes.METHOD, evaluate, cma, params, carry, maximize=True, has_aux=True)

    step = jax.jit(generation)  # the only compiled program: ask, λ DMPs, λ episodes, update
    carry = base.start(jax.random.PRNGKey(seed), cmaes.METHOD, jnp.zeros(n_basis), cma, params)
    best, mean, best_states = [], [], None
    for key in jax.random.split(jax.random.PRNGKey(seed + 1), generations):
        previous = float(carry.best_f)
        carry, metrics, (states, returns) = step(carry, key)
        best.append(float(metrics["best_f"]))
        mean.append(float(metrics["mean_f"]))
        if float(carry.best_f) < previous:  # this generation holds the best so far: keep its episode
            best_states = np.asarray(states)[int(np.argmax(returns))]
    y, _ = desired(config, template, carry.best_x)
    return task, np.asarray(best), np.asarray(mean), np.asarray(y), best_states


def plot(task, best, mean, y, x, out: Path) -> None:
    # x (T, 4): [x, θ, ẋ, θ̇] before each step of the best episode
    t = np.arange(x.shape[0]) * task.dt
    fig, axes = _gallery.figure(3)
    axes[0].plot(np.arange(1, len(best) + 1), best, label="best so far")
    axes[0].plot(np.arange(1, len(mean) + 1), mean, label="population mean")
    axes[0].set(xlabel="CMA-ES generation", ylabel="episode return", title="learning curve")
    axes[0].legend()
    axes[1].plot(t, y[: len(t)], "--", label="DMP desired cart x")
    axes[1].plot(t, x[:, 0], label="cart x (m)")
    axes[1].plot(t, np.cos(x[:, 1]), label="cos θ (1 = upright)")
    axes[1].set(xlabel="time (s)", title="learned swing-up")
    axes[1].legend(fontsize=8)
    ax = axes[2]
    frames = np.linspace(0, len(t) - 1, 12).astype(int)
    import matplotlib.pyplot as plt

    colors = plt.cm.viridis(np.linspace(0, 1, len(frames)))
    for i, c in zip(frames, colors, strict=True):
        cx, th = x[i, 0], x[i, 1]
        ax.plot([cx - 0.2, cx + 0.2], [0, 0], color=c, lw=4)
        ax.plot([cx, cx + np.sin(th)], [0, np.cos(th)], color=c, lw=1.5)  # pole tip at (x + sin θ, cos θ)
    ax.set(aspect="equal", xlabel="x (m)", ylabel="height (m)", title="cart-pole, dark → light = time")
    _gallery.save(fig, out)


def main(argv: list[str] | None = None) -> dict[str, float]:
    args = _gallery.parse(__doc__, NAME, argv)
    sizes = dict(horizon=40, n_basis=6, popsize=8, generations=3) if args.quick else {}
    sizes = dict(horizon=150, n_basis=8, popsize=16, generations=40) | sizes
    start = time.perf_counter()
    task, best, mean, y, x = train(**sizes)
    plot(task, best, mean, y, x, args.out)
    result = {
        "first_best_return": float(best[0]),
        "final_best_return": float(best[-1]),
        "upright_fraction": float(np.mean(np.cos(x[:, 1]) > 0.9)),  # of the best episode's steps
        "seconds": time.perf_counter() - start,
    }
    return _gallery.report(result, args.out)


if __name__ == "__main__":
    main()
    sys.exit(0)
