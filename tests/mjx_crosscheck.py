"""Float64 cross-validation of the MJX backend: :func:`errors`, checked by tests/test_sim.py in a
float64 interpreter of its own; ``JAX_ENABLE_X64=1 python -m tests.mjx_crosscheck`` prints them.

The maximum absolute errors, one JSON line:

* ``<task> reset`` / ``<task> 1s``: the MJX twin vs the analytic model, at reset (the
  balancers' push velocity jump) and over 1 s of the same random controls;
* ``mujoco-c rollout``: the balancers' MJX twins (2 and 4 links) vs ``mujoco.rollout``
  (MuJoCo C) over the same 1 s, from the same initial state;
* ``push mjx vs analytic`` / ``push mjx vs mujoco-c``: the 25 N·s shoulder push of the
  4-link model in MJX, the analytic chain and MuJoCo C (``mj_jac`` + ``mj_fullM``);
* ``dynamics next`` / ``dx`` / ``du``: the 4-link twin's ``MirrorTask.dynamics`` (a planner's
  model on MJX) linearised by ``MirrorTask.linearize`` vs the analytic planning model and its
  autodiff Jacobians: the next state and the two Jacobians.

Each task costs one compilation of :func:`run_steps` per backend (an MJX program takes many
seconds to compile): the MuJoCo C comparison reuses the twins' trajectories, and the 25 N·s
push is the initial state of the same program called with other parameters (the push is a
parameter, not part of the program), so nothing else is compiled.
"""

from __future__ import annotations

import json
import os

import jax
import jax.numpy as jnp
import numpy as np

from mpjax import policies, sim
from tasks import registry

MIRRORED = ["pendulum-swingup", "acrobot-swingup", "balance-2link", "balance-4link"]
BALANCERS = ["balance-2link", "balance-4link"]


def random_controls(task, steps, scale, seed=0):
    low, high = policies.uniform_params(task)
    return scale * jax.random.uniform(jax.random.PRNGKey(seed), (steps, task.spec.action_dim), low.dtype, low, high)


def run_steps(task, controls, key):
    """(T, S) states after each of the (T, A) controls, and the (S,) initial state."""

    def body(state, inp):
        t, u = inp
        state, _, _ = task.step(jax.random.fold_in(key, t), state, u)
        return state, state.x

    state = task.reset(key)
    return jax.lax.scan(body, state, (jnp.arange(controls.shape[0]), controls))[1], state.x


# one jitted function for every call: a task of the same structure (other parameter values)
# reuses its compilation
run_steps_jit = jax.jit(run_steps)


def overrides_of(name: str, **extra) -> tuple[dict, float]:
    """``(overrides, control scale)`` of the comparison of task ``name``."""
    overrides = {"dtype": "float64", **extra}
    if name.startswith("balance"):  # small torques keep the chain inside its valid range
        return {"control_noise_std": 0.0, "push_low": 10.0, "push_high": 10.0, **overrides}, 0.025
    return overrides, 0.5


def mirrored_errors() -> tuple[dict[str, float], dict[str, tuple]]:
    """The errors, and per task ``(mirror, controls (T, A), MJX states (T, S), MJX initial state (S,))``."""
    out, runs = {}, {}
    for name in MIRRORED:
        overrides, scale = overrides_of(name)
        analytic, mirror = registry.make(name, **overrides), registry.make(f"{name}-mjx", **overrides)
        controls = random_controls(analytic, round(1.0 / analytic.spec.dt), scale)
        xa, x0a = run_steps_jit(analytic, controls, jax.random.PRNGKey(1))
        xm, x0m = run_steps_jit(mirror, controls, jax.random.PRNGKey(1))
        out[f"{name} reset"] = float(np.abs(np.asarray(x0m) - np.asarray(x0a)).max())
        out[f"{name} 1s"] = float(np.abs(np.asarray(xm) - np.asarray(xa)).max())
        runs[name] = (mirror, np.asarray(controls), np.asarray(xm), np.asarray(x0m))
    return out, runs


def mujoco_c_error(name: str, mirror, controls: np.ndarray, xm: np.ndarray, x0m: np.ndarray) -> float:
    """MJX's states ``xm`` (T, S) vs MuJoCo C from the initial state ``x0m``, each control held
    for the twin's frame skip (the balancers' control noise is off and the torques are inside
    their limits, so the controls reach the actuators unchanged)."""
    import mujoco
    from mujoco import rollout as mj_rollout

    mj_model = sim.load_mjcf(registry.entry(f"{name}-mjx").mjcf(**overrides_of(name)[0]))
    nq, nv, skip = mj_model.nq, mj_model.nv, mirror.config.frame_skip
    mj_data = mujoco.MjData(mj_model)
    mj_data.qpos[:], mj_data.qvel[:] = x0m[:nq], x0m[nq:]
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    initial = np.empty(mujoco.mj_stateSize(mj_model, spec))
    mujoco.mj_getState(mj_model, mj_data, initial, spec)
    c_states, _ = mj_rollout.rollout(mj_model, mj_data, initial[None], np.repeat(controls, skip, axis=0)[None])
    c_x = c_states[0][skip - 1 :: skip, 1 : 1 + nq + nv]  # FULLPHYSICS: time, qpos, qvel, ...
    return float(np.abs(xm - c_x).max())


def push_errors(controls: np.ndarray) -> dict[str, float]:
    """The 25 N·s push: the initial states of :func:`run_steps` (already compiled for the 4-link
    tasks with the 10 N·s push of :func:`mirrored_errors`) vs MuJoCo C's jump."""
    import mujoco

    overrides, _ = overrides_of("balance-4link", push_low=25.0, push_high=25.0)
    analytic = registry.make("balance-4link", **overrides)
    mirror = registry.make("balance-4link-mjx", **overrides)
    xa = np.asarray(run_steps_jit(analytic, controls, jax.random.PRNGKey(0))[1])
    xm = np.asarray(run_steps_jit(mirror, controls, jax.random.PRNGKey(0))[1])
    mj_model = sim.load_mjcf(registry.entry("balance-4link-mjx").mjcf(**overrides))
    d = mujoco.MjData(mj_model)
    mujoco.mj_forward(mj_model, d)
    body = 3  # link2, the trunk; the shoulder is its end
    local = np.array([0.0, 0.0, float(analytic.params.push_distance[0])])
    point = d.xpos[body] + d.xmat[body].reshape(3, 3) @ local
    jacp = np.zeros((3, mj_model.nv))
    mujoco.mj_jac(mj_model, d, jacp, None, point, body)
    mass = np.zeros((mj_model.nv, mj_model.nv))
    mujoco.mj_fullM(mj_model, d, mass)
    c_jump = np.linalg.solve(mass, jacp.T @ np.array([25.0, 0.0, 0.0]))
    return {
        "push mjx vs analytic": float(np.abs(xm - xa).max()),
        "push mjx vs mujoco-c": float(np.abs(xm[4:] - c_jump).max()),
    }


def dynamics_errors() -> dict[str, float]:
    """``MirrorTask.dynamics`` (the planner's model on MJX) vs the analytic planning model
    ``constrain(advance(derivative, x, u))`` of the 4-link balancer: the next state and its
    Jacobians ∂x'/∂x, ∂x'/∂u (``MirrorTask.linearize``: forward mode through ``mjx.step``) at
    the post-push state, torques beyond the actuator limits."""
    overrides, _ = overrides_of("balance-4link")
    analytic = registry.make("balance-4link", **overrides)
    mirror = registry.make("balance-4link-mjx", **overrides)
    x = analytic.reset(jax.random.PRNGKey(0)).x
    # torques past the actuators' ctrlrange (±500, ±250, ...) on two joints: the planner's model is
    # not saturated (MuJoCo would clamp them, and their derivative would be 0)
    u = jnp.asarray([600.0, -300.0, 40.0, -10.0], x.dtype)

    def model(x, u):
        return analytic.constrain(analytic.advance(analytic.derivative, x, u))

    # the twin's through MirrorTask.linearize, column by column (its CPU path; vmap(jacfwd) through
    # mjx.step deadlocks XLA's CPU thread pool): x' = A x + B u + a at the linearisation point
    A, B, a = jax.jit(lambda x, u: mirror.linearize(x[None], u[None], batching="map"))(x, u)
    ours = (A[0] @ x + B[0] @ u + a[0], A[0], B[0])
    ref = jax.jit(lambda x, u: (model(x, u), *jax.jacfwd(model, argnums=(0, 1))(x, u)))(x, u)
    names = ("next", "dx", "du")
    errors = (float(np.abs(np.asarray(a) - np.asarray(b)).max()) for a, b in zip(ours, ref, strict=True))
    return {f"dynamics {n}": e for n, e in zip(names, errors, strict=True)}


def errors() -> dict[str, float]:
    """All the maximum absolute errors of the module docstring (needs x64 enabled)."""
    if not jax.config.jax_enable_x64:
        raise RuntimeError(f"run with JAX_ENABLE_X64=1 (got {os.environ.get('JAX_ENABLE_X64')!r})")
    out, runs = mirrored_errors()
    out["mujoco-c rollout"] = max(mujoco_c_error(name, *runs[name]) for name in BALANCERS)
    out.update(push_errors(runs["balance-4link"][1]))
    out.update(dynamics_errors())
    return out


def main() -> None:
    jax.config.update("jax_numpy_rank_promotion", "raise")
    print(json.dumps(errors()))


if __name__ == "__main__":
    main()
