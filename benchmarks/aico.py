"""Benchmark ``aico``: time of one AICO iteration on the 4-link balancer, against crocoddyl's BoxFDDP.

Problem (thesis Ch. 8 §8.7.2 with the intrinsic cost of eq. 8.3, N = 2 phases): task
``balance-4link`` without control noise, x = [q (4), q̇ (4)] in chain order (ankle, knee,
hip, shoulder), x₀ = ``task.reset(key).x`` (upright, with the velocity jump of the 25 N·s
push), dt = 0.01 s, T = 500 steps (5 s), F = one RK4 step per 10 ms (``substeps=1``: crocoddyl's
RK4 has no sub-steps, so both sides plan the same discrete model; the task's default is 2).
Cost per step t = 0 … T:

    c_t = s_t (x_t − g_i)ᵀ R_i (x_t − g_i) + u_tᵀ H_i u_t,   s_t = 1/dt at t = k₁ and t = T, else 1

phase 1 (t ≤ k₁ = 50, d₁ = 0.5 s) with the via-point g₁ = [q_via, 0], phase 2 with g₂ = 0
(upright at rest); R_i = diag(10² per angle, 1 per velocity), H_i = 10⁻⁵ I. Limits
(:func:`mpjax.planning.aico.make_limits`): torques ±``chain.torque_limit`` with w_u = 10³,
joint ranges ``chain.joint_low/high`` on the angles with w_x = 10⁴. Problem b of a batch has
q_via = [0.1, 0.3, −0.5, 0.2] + U[−0.05, 0.05]⁴ (problem 0: exactly q_via). Initial
trajectory: the straight line x₀ → g₁ (t = k₁) → g₂ (t = T), zero controls.

Ours: ``jit(vmap(aico.solve))`` over the B via-points, **float64** (``jax.enable_x64``),
``damping=1`` (no damping), ``rollout="linearized"`` (Algorithm 2). One iteration = (time of 6
iterations − time of 2) / 4, from one compiled program with ``max_iterations=6``:
``tolerance=0`` runs all 6, ``tolerance=1e30`` stops at the first convergence test (after
iteration 2); the two are run interleaved, ``ours_s`` is the median of the per-run differences
(≥ 5 runs), and every row checks that every problem ran exactly 2 and 6 iterations.
``ours_f32_s`` is the same measurement in float32 (largest batch only, not in ``--quick``;
``None`` where a float32 problem had a rejected iterate within the 6): the per-iteration cost a float32 solver would
have, although float32 does not solve this problem (below). Choices, measured on this problem
(B = 1, up to 150 iterations):

* float64, linearised rollout: η = 1 converges in 16 iterations, η = 0.5 in 60, to the same
  cost; the ``conv_*`` columns (problem 0, η = 1, tolerance 10⁻⁴ relative, up to 100
  iterations) give its iterations, cost, final state and largest torque-limit excess, and
  ``conv_replay_cost`` the cost of its controller replayed on the nonlinear model with clipped
  torques;
* float64, ``rollout="nonlinear"``: no convergence (η = 1 and 0.5; iterates rejected as
  non-finite, torques 65–90 N·m over the limits after 150 iterations);
* float32: no convergence with either rollout or η (torques 100–900 N·m over the limits after
  150 iterations). At the converged float64 trajectory the float32 backward pass gives gains
  with relative errors 0.1–1 for t ≲ 200 (H = 10⁻⁵ I makes the messages ill-conditioned).
  float64 is also crocoddyl's precision.

Peer: crocoddyl (C++; a pinocchio model of :mod:`mpjax.dynamics.nlink`'s chain, built by
:func:`pinocchio_chain`; ``DifferentialActionModelFreeFwdDynamics`` +
``IntegratedActionModelRK`` (RK4, dt = 0.01); costs ``ResidualModelState`` with
``ActivationModelWeightedQuad`` (weights 2 s_t r_i / dt: crocoddyl's running cost is
dt · RK-quadrature of ½‖r‖²_W, its terminal cost ½‖r‖²_W), ``ResidualModelControl`` (2 h_i / dt),
joint ranges and torque limits as ``ActivationModelQuadraticBarrier`` costs with weights
2 w_x / dt and 2 w_u / dt (AICO's switched penalties exactly), solved by ``SolverBoxFDDP`` with
the torque limits also as its hard control bounds. Why BoxFDDP: from the same straight line,
FDDP with the penalties alone stalls (line-search step → 0, gaps 0.7 after 20 iterations), DDP
diverges, and BoxFDDP with the bounds but without the torque penalty accepts a step to cost
3.5·10⁸ at iteration 16; BoxFDDP with both converges. One iteration = (time of
``solve(maxiter=6)`` − ``solve(maxiter=2)``) / 4 from the same start (``th_stop = 1e-300``;
crocoddyl needs it > 0), medians of 5 runs, per problem, on ``PEER_PROBLEMS`` problems; the
B-problem time ``peer_s`` is B × their mean (crocoddyl solves one problem at a time, its
``ShootingProblem`` with ``nthreads`` threads within a problem), so the B = 256 and 4096 peer
times are extrapolated. Its iterations include its line search (up to 10 rollouts), AICO's have
none; ``peer_mean_iteration_s`` is its converged solve's time / its iterations. ``croc_cost`` is
crocoddyl's converged solution (problem 0, up to 200 iterations) evaluated with *our* cost on the
rollout of its controls (its own cost, ``croc_own_cost``, integrates the running cost by RK4
quadrature, so the optima differ slightly); ``croc_iterations`` its iterations. Before timing,
the benchmark asserts that pinocchio's ABA, crocoddyl's forward dynamics and its RK4 step match
mpjax's model (``peer_check_*``: max relative errors; a pinocchio that does not match the
crocoddyl binary gives silently wrong dynamics: crocoddyl 3.2.1 with pinocchio 4.1.0 did).

Sweeps (``aico.Config.sweep``): every row names its sweep, ``sequential`` (one ``lax.scan``
step per time step) or ``parallel`` (associative scans, O(log T) deep); on the CPU the parallel
sweep is timed at B = 1 only. At the largest batch the row also gives the parts of one iteration
timed alone at the straight-line start (``linearize_s``: Jacobians of F and the cost expansion,
parallel over t in both sweeps; ``backward_s``; ``rollout_s``), and ``ours_f32_s`` (float32; the
sequential sweep then runs the square-root backward pass, ``aico.Config.factor="auto"``).
Progress lines go to stderr as each case finishes.

On the CPU the batch sizes are B ∈ {1, 256} (on a 2-core CPU one float64 iteration costs
8–12 ms per problem at any B, so B = 4096 would take ~40 s per iteration and ~10 GB); on a GPU
B ∈ {1, 256, 4096}. ``--quick``: B ∈ {1, 4}, T = 100 steps, float64 only.
"""

from __future__ import annotations

import contextlib
import importlib.metadata
import statistics
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from mpjax.host.bench import MIN_REPEATS, Benchmark, Timing, register, row, time_python
from mpjax.planning import aico

TASK = "balance-4link"
HORIZON = 500
QUICK_HORIZON = 100
VIA_TIME = 0.5  # d₁ (s)
Q_VIA = (0.1, 0.3, -0.5, 0.2)
VIA_SPREAD = 0.05
ANGLE_WEIGHT, VELOCITY_WEIGHT, TORQUE_WEIGHT = 1e2, 1.0, 1e-5
U_WEIGHT, X_WEIGHT = 1e3, 1e4
DAMPING = 1.0
ITERS = (2, 6)  # one iteration = (time of 6 − time of 2) / 4
STOP_TOLERANCE = 1e30  # stops at the first convergence test (iteration 2)
CONV_ITERATIONS = 100
CONV_TOLERANCE = 1e-4
CPU_BATCHES = (1, 256)
GPU_BATCHES = (1, 256, 4096)
QUICK_BATCHES = (1, 4)
PEER_PROBLEMS = 4
QUICK_PEER_PROBLEMS = 2
PEER_CONV_ITERATIONS = 200


# ---------------------------------------------------------------------------------------
# The problem (mpjax side)


class Problem:
    """The 4-link balancing problem of the module docstring at one dtype and horizon."""

    def __init__(self, horizon: int, dtype: str):
        from tasks import registry

        self.task = registry.make(TASK, control_noise_std=0.0, substeps=1, horizon=horizon, dtype=dtype)
        self.dtype = self.task.dtype
        self.dt = self.task.config.dt
        self.horizon = horizon
        self.k1 = round(VIA_TIME / self.dt)
        self.x0 = self.task.reset(jax.random.key(0)).x
        chain = self.task.params.chain
        tl = np.asarray(chain.torque_limit, np.float64)
        n = chain.n_links
        self.limits = aico.make_limits(
            2 * n,
            n,
            u_low=-tl,
            u_high=tl,
            u_weight=U_WEIGHT,
            x_low=np.concatenate([np.asarray(chain.joint_low), np.full(n, -np.inf)]),
            x_high=np.concatenate([np.asarray(chain.joint_high), np.full(n, np.inf)]),
            x_weight=X_WEIGHT,
            dtype=self.dtype,
        )
        self.r = jnp.asarray([ANGLE_WEIGHT] * n + [VELOCITY_WEIGHT] * n, self.dtype)
        self.h = jnp.full((n,), TORQUE_WEIGHT, self.dtype)

    def dynamics(self, x, u):
        return self.task.advance(self.task.derivative, x, u)

    def cost(self, g1):
        """c(x, u, t) of eq. 8.3 (N = 2) for the via-point state g1 (n,)."""
        k1, T, dt, r, h = self.k1, self.horizon, self.dt, self.r, self.h

        def c(x, u, t):
            g = jnp.where(t <= k1, g1, jnp.zeros_like(g1))
            scale = jnp.where((t == k1) | (t == T), 1.0 / dt, 1.0)  # end of each phase: × 1/dt
            e = x - g
            return scale * jnp.sum(r * e * e) + jnp.sum(h * u * u)

        return c

    def via_states(self, batch: int) -> jax.Array:
        """(B, n) via-point states [q_via_b, 0]."""
        rng = np.random.default_rng(0)
        q = np.asarray(Q_VIA) + rng.uniform(-VIA_SPREAD, VIA_SPREAD, (batch, len(Q_VIA)))
        q[0] = Q_VIA
        return jnp.asarray(np.concatenate([q, np.zeros_like(q)], axis=1), self.dtype)

    def initial(self, g1):
        """Straight line x₀ → g₁ → 0 (T + 1, n) and zero controls (T, m)."""
        waypoints = jnp.stack([g1, jnp.zeros_like(g1)])
        xs = aico.straight_line(self.x0, waypoints, jnp.array([self.k1, self.horizon]), self.horizon)
        return xs, jnp.zeros((self.horizon, self.task.action_dim), self.dtype)

    def solve(self, g1, max_iterations: int, tolerance, sweep: str = "sequential"):
        params = aico.default_params(self.x0.shape[0], damping=DAMPING, dtype=self.dtype)
        params = params.replace(tolerance=jnp.asarray(tolerance, self.dtype))
        xs, us = self.initial(g1)
        config = aico.Config(max_iterations=max_iterations, rollout="linearized", sweep=sweep)
        return aico.solve(config, params, self.dynamics, self.cost(g1), self.x0, xs, us, self.limits)

    def batched(self, max_iterations: int, sweep: str = "sequential"):
        """(g1s (B, n), tolerance ()) -> (costs (B,), iterations (B,)) of the vmapped solve."""

        def run(g1s, tolerance):
            plans = jax.vmap(lambda g: self.solve(g, max_iterations, tolerance, sweep))(g1s)
            return plans.cost, plans.iterations

        return run

    def phases(self, sweep: str):
        """The three parts of one iteration, each (g1s (B, n)) -> arrays, at the straight-line start.

        ``linearize`` (Jacobians of F and the cost expansion along the trajectory: parallel over
        t in both sweeps), ``backward`` (messages + controller), ``rollout`` (the controller on
        the linearised model). Their inputs are computed once outside the timed calls.
        """
        backward = aico._backward_parallel if sweep == "parallel" else aico._backward
        rollout = aico._rollout_linearized_parallel if sweep == "parallel" else aico._rollout_linearized
        q = jnp.zeros((self.x0.shape[0],), self.dtype)

        def linearize(g1):
            xs, us = self.initial(g1)
            return aico._linearize(self.dynamics, xs, us) + aico._expand_cost(self.cost(g1), xs, us, self.limits)

        def back(lin):
            A, B, a, R, r, H, h = lin
            return backward(A, B, a, R, r, H, h, q)[:2]

        def roll(lin, controller):
            A, B, a = lin[:3]
            return rollout(A, B, a, *controller, self.x0)

        return jax.vmap(linearize), jax.vmap(back), jax.vmap(roll)

    def replay_cost(self, g1, controller) -> jax.Array:
        """Our cost of the controller run on the nonlinear model with clipped torques."""
        lim = self.task.params.chain.torque_limit

        def step(x, t):
            u = jnp.clip(controller(x, t), -lim, lim)
            return self.dynamics(x, u), (x, u)

        xT, (xs, us) = jax.lax.scan(step, self.x0, jnp.arange(self.horizon))
        xs = jnp.concatenate([xs, xT[None]])
        return aico.intrinsic_cost(self.cost(g1), xs, us, self.limits), xT

    def cost_of(self, g1, xs, us) -> float:
        xs, us = jnp.asarray(xs, self.dtype), jnp.asarray(us, self.dtype)
        return float(aico.intrinsic_cost(self.cost(g1), xs, us, self.limits))


def _x64(dtype: str):
    return jax.enable_x64(True) if dtype == "float64" else contextlib.nullcontext()


def _iteration_time(
    problem: Problem, g1s, sweep: str = "sequential", repeats: int = MIN_REPEATS
) -> tuple[Timing, dict]:
    """One iteration from the k₁/k₂ difference of one compiled program; checks the iteration counts.

    The program has ``max_iterations = k₂``; ``tolerance = 0`` runs all k₂ iterations,
    ``tolerance = STOP_TOLERANCE`` meets the convergence test at its first chance (the second
    iteration, k₁ = 2). The two are run interleaved.
    """
    k1, k2 = ITERS
    fn = problem.batched(k2, sweep)
    tolerances = [jnp.asarray(STOP_TOLERANCE, problem.dtype), jnp.asarray(0.0, problem.dtype)]
    t0 = time.perf_counter()
    compiled = jax.jit(fn).lower(g1s, tolerances[0]).compile()
    compile_s = time.perf_counter() - t0
    for tol, k in zip(tolerances, ITERS, strict=True):
        _, its = jax.block_until_ready(compiled(g1s, tol))  # warm-up
        if not np.all(np.asarray(its) == k):
            raise RuntimeError(f"aico benchmark: expected {k} iterations, ran {np.unique(np.asarray(its)).tolist()}")
    runs: list[list[float]] = [[], []]
    for _ in range(repeats):
        for i, tol in enumerate(tolerances):
            t0 = time.perf_counter()
            jax.block_until_ready(compiled(g1s, tol))
            runs[i].append(time.perf_counter() - t0)
    per_iteration = tuple((b - a) / (k2 - k1) for a, b in zip(runs[0], runs[1], strict=True))
    extra = {f"ours_solve_{k}_iterations_s": statistics.median(r) for k, r in zip(ITERS, runs, strict=True)}
    return Timing(compile_s, per_iteration), extra


def _phase_times(problem: Problem, g1s, sweep: str) -> dict:
    """Median seconds of each part of one iteration (:meth:`Problem.phases`), B = len(g1s)."""
    linearize, backward, rollout = (jax.jit(f) for f in problem.phases(sweep))
    lin = jax.block_until_ready(linearize(g1s))
    controller = jax.block_until_ready(backward(lin))
    parts = dict(linearize=(linearize, (g1s,)), backward=(backward, (lin,)), rollout=(rollout, (lin, controller)))
    out = {}
    for name, (fn, args) in parts.items():
        timing = time_python(lambda fn=fn, args=args: jax.block_until_ready(fn(*args)))
        out[f"{name}_s"] = timing.median_s
    return out


def _convergence(problem: Problem) -> dict:
    """Solve problem 0 to convergence (float64): iterations, cost, final state, nonlinear replay."""
    g1 = problem.via_states(1)[0]

    def run(g1):
        plan = problem.solve(g1, CONV_ITERATIONS, CONV_TOLERANCE)
        replay, xT = problem.replay_cost(g1, plan.controller)
        return plan, replay, xT

    plan, replay, xT = jax.jit(run)(g1)
    n = problem.task.action_dim
    tl = np.asarray(problem.task.params.chain.torque_limit)
    return dict(
        conv_iterations=int(plan.iterations),
        conv_converged=bool(plan.converged),
        conv_nonfinite=bool(plan.nonfinite),
        conv_cost=float(plan.cost),
        conv_replay_cost=float(replay),
        conv_final_angle_max=float(jnp.abs(xT[:n]).max()),
        conv_final_velocity_max=float(jnp.abs(xT[n:]).max()),
        conv_torque_over_limit=float(np.max(np.abs(np.asarray(plan.controls)) - tl)),
    )


# ---------------------------------------------------------------------------------------
# The peer: crocoddyl


def pinocchio_chain(chain):
    """A pinocchio model of an :mod:`mpjax.dynamics.nlink` chain (revolute z joints in the x–y plane).

    Link i's frame has the link along +y (nlink's u(φ) = (−sin φ, cos φ) is R_z(φ) e_y); joint
    i + 1 sits at (0, l_i) and carries the joint offset o_{i+1} as a fixed rotation; the centre
    of mass is at (0, c_i), the inertia I_i about z (the other axes do not enter a planar
    chain); gravity −g e_y; no friction (nlink's friction must be zero).
    """
    import pinocchio as pin

    length, mass, com, inertia, offset, friction = (
        np.asarray(getattr(chain, f), np.float64) for f in ("length", "mass", "com", "inertia", "offset", "friction")
    )
    if np.any(friction != 0):
        raise ValueError(f"pinocchio_chain: friction={friction.tolist()} is not modelled; it must be 0")
    model = pin.Model()
    parent = 0
    for i in range(len(mass)):
        position = np.zeros(3) if i == 0 else np.array([0.0, length[i - 1], 0.0])
        placement = pin.SE3(pin.utils.rotate("z", float(offset[i])), position)
        joint = model.addJoint(parent, pin.JointModelRZ(), placement, f"joint{i}")
        body = pin.Inertia(float(mass[i]), np.array([0.0, com[i], 0.0]), np.eye(3) * inertia[i])
        model.appendBodyToJoint(joint, body, pin.SE3.Identity())
        parent = joint
    model.gravity.linear = np.array([0.0, -float(chain.gravity), 0.0])
    return model


def check_peer_dynamics(problem: Problem, samples: int = 20, seed: int = 0) -> dict:
    """Max relative errors of pinocchio's ABA, crocoddyl's forward dynamics and RK4 step vs mpjax.

    Raises ``AssertionError`` above 1e-6 (float64): the peer must integrate the same model.
    """
    import crocoddyl
    import pinocchio as pin

    from mpjax.dynamics import nlink

    chain = problem.task.params.chain
    model = pinocchio_chain(chain)
    data = model.createData()
    state = crocoddyl.StateMultibody(model)
    n = model.nv
    dam = crocoddyl.DifferentialActionModelFreeFwdDynamics(
        state, crocoddyl.ActuationModelFull(state), crocoddyl.CostModelSum(state, n)
    )
    iam = crocoddyl.IntegratedActionModelRK(dam, crocoddyl.RKType.four, problem.dt)
    dam_data, iam_data = dam.createData(), iam.createData()
    accel = jax.jit(lambda x, u: nlink.forward_dynamics(chain, x[:n], x[n:], u))
    step = jax.jit(problem.dynamics)
    rng = np.random.default_rng(seed)
    err = dict(aba=0.0, crocoddyl_accel=0.0, crocoddyl_rk4=0.0)
    rel = lambda a, b: float(np.abs(a - b).max() / max(1.0, np.abs(b).max()))  # noqa: E731
    for _ in range(samples):
        x = np.concatenate([rng.uniform(-1.5, 1.5, n), rng.uniform(-3.0, 3.0, n)])
        u = rng.uniform(-1.0, 1.0, n) * np.asarray(chain.torque_limit)
        ref = np.asarray(accel(jnp.asarray(x, problem.dtype), jnp.asarray(u, problem.dtype)), np.float64)
        err["aba"] = max(err["aba"], rel(pin.aba(model, data, x[:n], x[n:], u), ref))
        dam.calc(dam_data, x, u)
        err["crocoddyl_accel"] = max(err["crocoddyl_accel"], rel(np.asarray(dam_data.xout), ref))
        iam.calc(iam_data, x, u)
        ref_step = np.asarray(step(jnp.asarray(x, problem.dtype), jnp.asarray(u, problem.dtype)), np.float64)
        err["crocoddyl_rk4"] = max(err["crocoddyl_rk4"], rel(np.asarray(iam_data.xnext), ref_step))
    bad = {k: v for k, v in err.items() if not v <= 1e-6}
    if bad:
        raise AssertionError(
            f"crocoddyl/pinocchio disagree with mpjax's 4-link model: {bad} (relative, float64). A pinocchio "
            "release that does not match the crocoddyl binary gives wrong dynamics (crocoddyl 3.2.1 needs "
            "pinocchio 4.0: pip install 'pin==4.0.*')"
        )
    return err


class CrocoddylProblem:
    """The same problem as a crocoddyl ``ShootingProblem`` (module docstring) for one via-point."""

    def __init__(self, problem: Problem, g1: np.ndarray):
        import crocoddyl

        chain = problem.task.params.chain
        model = pinocchio_chain(chain)
        state = crocoddyl.StateMultibody(model)
        actuation = crocoddyl.ActuationModelFull(state)
        n, dt = model.nv, problem.dt
        r = np.asarray(problem.r, np.float64)
        h = np.asarray(problem.h, np.float64)
        tl = np.asarray(chain.torque_limit, np.float64)
        big = 1e10  # "no bound" on the velocities of the joint-range barrier
        x_low = np.concatenate([np.asarray(chain.joint_low, np.float64), np.full(n, -big)])
        x_high = np.concatenate([np.asarray(chain.joint_high, np.float64), np.full(n, big)])

        def node(goal, scale, terminal=False):
            f = 1.0 if terminal else 1.0 / dt  # running cost = dt · ∫ ½‖·‖²_W: undo the dt
            costs = crocoddyl.CostModelSum(state, n)
            goal_cost = crocoddyl.CostModelResidual(
                state,
                crocoddyl.ActivationModelWeightedQuad(2.0 * scale * f * r),
                crocoddyl.ResidualModelState(state, goal, n),
            )
            costs.addCost("goal", goal_cost, 1.0)
            barrier = crocoddyl.ActivationModelQuadraticBarrier(crocoddyl.ActivationBounds(x_low, x_high))
            costs.addCost(
                "joint_range",
                crocoddyl.CostModelResidual(state, barrier, crocoddyl.ResidualModelState(state, np.zeros(2 * n), n)),
                2.0 * X_WEIGHT * f,
            )
            if not terminal:
                control = crocoddyl.CostModelResidual(
                    state, crocoddyl.ActivationModelWeightedQuad(2.0 * f * h), crocoddyl.ResidualModelControl(state, n)
                )
                costs.addCost("torque", control, 1.0)
                u_barrier = crocoddyl.ActivationModelQuadraticBarrier(crocoddyl.ActivationBounds(-tl, tl))
                costs.addCost(
                    "torque_limit",
                    crocoddyl.CostModelResidual(state, u_barrier, crocoddyl.ResidualModelControl(state, n)),
                    2.0 * U_WEIGHT * f,
                )
            dam = crocoddyl.DifferentialActionModelFreeFwdDynamics(state, actuation, costs)
            iam = crocoddyl.IntegratedActionModelRK(dam, crocoddyl.RKType.four, 0.0 if terminal else dt)
            if not terminal:
                iam.u_lb, iam.u_ub = -tl, tl  # BoxFDDP's hard torque bounds
            return iam

        g1 = np.asarray(g1, np.float64)
        T, k1 = problem.horizon, problem.k1
        running = [node(g1 if t <= k1 else np.zeros(2 * n), 1.0 / dt if t == k1 else 1.0) for t in range(T)]
        terminal = node(np.zeros(2 * n), 1.0 / dt, terminal=True)
        self.x0 = np.asarray(problem.x0, np.float64)
        self.problem = crocoddyl.ShootingProblem(self.x0, running, terminal)
        xs, us = problem.initial(jnp.asarray(g1, problem.dtype))
        self.xs0 = list(np.asarray(xs, np.float64))
        self.us0 = list(np.asarray(us, np.float64))

    def solve(self, maxiter: int, th_stop: float = 1e-300):
        import crocoddyl

        solver = crocoddyl.SolverBoxFDDP(self.problem)
        solver.th_stop = th_stop
        solver.solve(self.xs0, self.us0, maxiter, False)
        return solver


def _peer(problem: Problem, n_problems: int) -> dict:
    """crocoddyl: seconds per BoxFDDP iteration per problem (mean over problems) and its convergence."""
    import crocoddyl

    k1, k2 = ITERS
    g1s = np.asarray(problem.via_states(n_problems), np.float64)
    per_problem = []
    for g1 in g1s:
        croc = CrocoddylProblem(problem, g1)
        for k in ITERS:
            if croc.solve(k).iter != k:
                raise RuntimeError(f"aico benchmark: crocoddyl maxiter={k} stopped early")
        a = time_python(lambda croc=croc: croc.solve(k1))
        b = time_python(lambda croc=croc: croc.solve(k2))
        per_problem.append((b.median_s - a.median_s) / (k2 - k1))
    croc = CrocoddylProblem(problem, g1s[0])
    solver = croc.solve(PEER_CONV_ITERATIONS, th_stop=1e-9)
    converged_s = time_python(lambda: croc.solve(PEER_CONV_ITERATIONS, th_stop=1e-9)).median_s
    us = np.array(solver.us)
    xs = np.array(croc.problem.rollout(list(us)))
    return dict(
        iteration_s=float(np.mean(per_problem)),
        peer_iteration_spread=float(np.max(per_problem) / np.min(per_problem)),
        name=(
            f"crocoddyl {crocoddyl.__version__} SolverBoxFDDP (C++, ShootingProblem nthreads="
            f"{croc.problem.nthreads}), looped over problems: measured on {n_problems}, × B"
        ),
        peer_converged_solve_s=converged_s,
        peer_mean_iteration_s=converged_s / max(int(solver.iter), 1),
        croc_iterations=int(solver.iter),
        croc_cost=problem.cost_of(jnp.asarray(g1s[0]), xs, us),
        croc_own_cost=float(solver.cost),
        croc_final_angle_max=float(np.abs(xs[-1][: len(us[0])]).max()),
    )


def _crocoddyl_available() -> bool:
    try:
        import crocoddyl  # noqa: F401
    except ImportError:
        return False
    return True


# ---------------------------------------------------------------------------------------


def _progress(message: str) -> None:
    print(f"[aico] {message}", file=sys.stderr, flush=True)


def _sweeps(platform: str, batch: int) -> tuple[str, ...]:
    """The sweeps timed at a batch size: both on a GPU; on the CPU the parallel one at B = 1 only
    (it does ~2–3× the arithmetic of the sequential one, which a CPU runs at full speed)."""
    return ("sequential", "parallel") if platform != "cpu" or batch == 1 else ("sequential",)


def run(quick: bool, sizes: tuple[int, ...] | None = None) -> list[dict]:
    platform = jax.devices()[0].platform
    batches = sizes or (QUICK_BATCHES if quick else (CPU_BATCHES if platform == "cpu" else GPU_BATCHES))
    horizon = QUICK_HORIZON if quick else HORIZON
    cases = [(b, sweep) for b in batches for sweep in _sweeps(platform, b)]
    with jax.default_matmul_precision("highest"):
        with jax.enable_x64(True):
            problem = Problem(horizon, "float64")
            common = dict(task=TASK, horizon=horizon, dt=problem.dt, substeps=1, damping=DAMPING, iterations=ITERS)
            common.update(_convergence(problem))
            _progress(f"converged solve: {common}")
            peer = None
            if _crocoddyl_available():
                common.update({f"peer_check_{k}": v for k, v in check_peer_dynamics(problem).items()})
                peer = _peer(problem, QUICK_PEER_PROBLEMS if quick else PEER_PROBLEMS)
                common.update({k: v for k, v in peer.items() if k.startswith(("croc_", "peer_"))})
            timings, phases = {}, {}
            for c in cases:  # progress on stderr: a run cut off by a time limit still tells what it measured
                t0 = time.perf_counter()
                timings[c] = _iteration_time(problem, problem.via_states(c[0]), c[1])
                if c[0] == max(batches):  # the parts of an iteration at the largest batch only (compiles)
                    phases[c] = _phase_times(problem, problem.via_states(c[0]), c[1])
                _progress(
                    f"B={c[0]} {c[1]} float64: {timings[c][0].median_s:.4g} s/iteration, compile "
                    f"{timings[c][0].compile_s:.3g} s, phases {phases.get(c)} ({time.perf_counter() - t0:.0f} s)"
                )
        f32 = dict.fromkeys(cases)
        if not quick:  # the same code in float32 (the quick run checks the float64 path only)
            problem32 = Problem(horizon, "float32")
            for c in [c for c in cases if c[0] == max(batches)]:  # float32 at the largest batch only
                # RuntimeError: a float32 problem went non-finite within the timed iterations
                with contextlib.suppress(RuntimeError):
                    f32[c] = _iteration_time(problem32, problem32.via_states(c[0]), c[1])[0].median_s
                _progress(f"B={c[0]} {c[1]} float32: {f32[c]} s/iteration")
    rows = []
    versions = {d: _version(d) for d in ("crocoddyl", "pin")}
    for b, sweep in cases:
        timing, extra = timings[b, sweep]
        rows.append(
            row(
                f"{TASK} T={horizon} B={b}, one AICO iteration (float64, {sweep})",
                timing,
                peer["name"] if peer else None,
                peer["iteration_s"] * b if peer else None,
                batch=b,
                sweep=sweep,
                ours_f32_s=f32[b, sweep],
                us_per_problem_iteration=timing.median_s / b * 1e6,
                **phases.get((b, sweep), {}),
                **extra,
                **common,
                peer_versions=versions,
            )
        )
    return rows


def _version(dist: str) -> str | None:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return None


register(
    Benchmark(
        name="aico",
        description="One AICO iteration (s) on the 4-link balancer (thesis Ch. 8, T = 500) for B problems, "
        "vmapped, vs crocoddyl's BoxFDDP looped over problems.",
        run=run,
        notes=__doc__.split("\n\n", 1)[1].strip(),
    )
)
