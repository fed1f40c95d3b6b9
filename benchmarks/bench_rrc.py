"""Tick time of the QP resolved-rate controller, with OSQP and DAQP, against pink's solve_ik.

A tick is one ``ResolvedRateController.step``: the model's kinematics (``evaluate`` with margin
gradients), the QP assembly and the solve. The controller runs in closed loop on the
Tsai-Tahmasebi robot (forward kinematics between ticks, not timed) tracking a 1 cm circle at
1 Hz with feedforward, with travel, velocity, acceleration, foot speed/acceleration limits and the
singularity barrier. pink's ``solve_ik`` (one ``FrameTask``, the same OSQP backend through
qpsolvers) runs on pinocchio's six-joint sample manipulator in the same process.

A second workload is a step-target one (travel +-8 cm, from rest, random offsets up
to 4 cm / 0.2 rad, retargeted twice per 0.9 s episode). Both run with the default backend, OSQP,
DAQP and the compiled active-set solver (``solver="active-set"``: the whole tick is one
compiled call, see :mod:`planner.control._fused`); pink runs with OSQP, DAQP and, registered
with qpsolvers for this benchmark only (:func:`register_active_set`), the controller's own
active-set solver, so each ratio compares the two with the same QP solver.

Run: ``python benchmarks/bench_rrc.py [--ticks N] [--episodes E]``. Prints per workload and
solver the median, p99, p99.9 and max tick time, p99.9 over the median, the largest iteration
count and the number of fallback ticks, the circle's default ticks replayed with nothing between
them (the tick's own work, against the closed loop's), the first tick of each step episode (a
controller just built with ``warmup=``, starting from rest: its QP has no working set to start
from and the CPU caches hold the construction's work), pink's ratio to the controller per QP
solver, and the load average (the machine is shared: read the tails with it).
"""

from __future__ import annotations

import argparse
import math
import os
import time
import warnings

import numpy as np

from planner import MotorLimits, ResolvedRateController, SingularityMargin
from screwkin import Pose
from screwkin.manipulators import TsaiTahmasebi

DT = 1e-3
HOME = Pose(np.array([0.0, 0.0, 0.17]), np.eye(3))


def _reference(k: int) -> tuple[Pose, np.ndarray]:
    t = k * DT
    w, r = 2 * math.pi, 0.01
    p = HOME.position + np.array([r * math.sin(w * t), r * (1 - math.cos(w * t)), 0.0])
    v = np.array([0, 0, 0, r * w * math.cos(w * t), r * w * math.sin(w * t), 0.0])
    return Pose(p, np.eye(3)), v


def _setup(solver: str | None):
    model = TsaiTahmasebi.symmetric(platform_radius=0.1, limb_length=0.25)
    q = np.asarray(model.inverse_kinematics(HOME), dtype=float)
    limits = MotorLimits(
        velocity=0.5,
        acceleration=5.0,
        lower=q - 0.03,
        upper=q + 0.03,
        foot_speed=0.5,
        foot_acceleration=6.0,
    )
    kw = {} if solver is None else {"solver": solver}
    ctrl = ResolvedRateController(
        model, limits, SingularityMargin(0.2, 0.05), DT, warmup=HOME, **kw
    )
    return model, q, ctrl


def rrc_circle(
    solver: str | None, ticks: int, record: list | None = None
) -> tuple[np.ndarray, np.ndarray, int]:
    """Tick times (s), iterations and fallbacks of the gentle circle; with ``record``, each
    tick's inputs and command ``(q, pose, target, feedforward, qdot)`` appended to it."""
    model, q, ctrl = _setup(solver)
    refs = [_reference(k) for k in range(ticks)]
    pose = HOME
    out, its, fallbacks = np.empty(ticks), np.empty(ticks), 0
    for k in range(ticks):
        target, ff = refs[k]
        t0 = time.perf_counter()
        u = ctrl.step(q, pose, target, ff)
        out[k] = time.perf_counter() - t0
        rep = ctrl.last
        its[k], fallbacks = rep.iterations, fallbacks + (rep.status == "fallback")
        if record is not None:
            record.append((q, pose, target, ff, u))
        q = q + DT * u
        pose = model.forward_kinematics(q, pose)
    return out, its, fallbacks


def rrc_replay(record: list) -> tuple[np.ndarray, bool]:
    """Tick times (s) of the ticks ``record``ed by :func:`rrc_circle` on the default backend,
    replayed on a fresh controller with nothing between them (the tick's own work, with the
    caches holding only the controller), and whether the commands are the recorded ones, bit
    for bit."""
    _, _, ctrl = _setup(None)
    replay, same = np.empty(len(record)), True
    for k, (q, pose, target, ff, command) in enumerate(record):
        t0 = time.perf_counter()
        u = ctrl.step(q, pose, target, ff)
        replay[k] = time.perf_counter() - t0
        same = same and np.array_equal(u, command)
    return replay, same


#: Ticks of one episode of the step-target workload.
STEP_TICKS = 900


def rrc_steps(
    solver: str | None, episodes: int, ticks: int = STEP_TICKS, seed: int = 0
) -> tuple[np.ndarray, np.ndarray, int]:
    """The step-target workload: travel +-8 cm, from rest, random offsets up to
    4 cm / 0.2 rad, retargeted twice per episode (a new controller per episode)."""
    model = TsaiTahmasebi.symmetric(platform_radius=0.1, limb_length=0.25)
    q0 = np.asarray(model.inverse_kinematics(HOME), dtype=float)
    limits = MotorLimits(
        velocity=0.5, acceleration=5.0, lower=q0 - 0.08, upper=q0 + 0.08,
        foot_speed=0.5, foot_acceleration=6.0,
    )  # fmt: skip
    kw = {} if solver is None else {"solver": solver}
    rng = np.random.default_rng(seed)
    out, its, fallbacks = [], [], 0
    for _ in range(episodes):
        ctrl = ResolvedRateController(
            model, limits, SingularityMargin(0.2, 0.05), DT, warmup=HOME, **kw
        )
        q, pose = q0.copy(), HOME
        for k in range(ticks):
            if k % (ticks // 3) == 0:
                offset = rng.uniform(-0.04, 0.04, 3)
                target = Pose.from_rotvec(HOME.position + offset, rng.uniform(-0.2, 0.2, 3))
            t0 = time.perf_counter()
            u = ctrl.step(q, pose, target)
            out.append(time.perf_counter() - t0)
            rep = ctrl.last
            its.append(rep.iterations)
            fallbacks += rep.status == "fallback"
            q = q + DT * u
            pose = model.forward_kinematics(q, pose)
    return np.array(out), np.array(its), fallbacks


#: The name our compiled active-set solver is registered under in qpsolvers, for pink.
ACTIVE_SET_QPSOLVERS = "screwplan-active-set"


def register_active_set() -> None:
    """Register :func:`planner.control.active_set.solve_dense` with qpsolvers (for this
    benchmark only) so pink's ``solve_ik`` can run on the solver the controller's default
    uses: qpsolvers keeps its solve functions in a dict by name, and pink passes its problem to
    ``qpsolvers.solve_problem(problem, solver=name)``. Like pink's DAQP call through qpsolvers,
    every solve starts cold (qpsolvers gives DAQP no working set to start from)."""
    from qpsolvers.solution import Solution
    from qpsolvers.solvers import available_solvers, dense_solvers, solve_function

    from planner.control.active_set import SOLVED, ActiveSetWorkspace, solve_dense

    work: dict[tuple[int, int], ActiveSetWorkspace] = {}

    def solve_problem(problem, initvals=None, verbose=False, **kwargs):
        P, q, G, h, A, b, lb, ub = problem.unpack_as_dense()
        n = q.size
        # G x <= h and A x = b as the rows lo <= [G; A] x <= hi
        G = np.zeros((0, n)) if G is None else G
        A, b = (np.zeros((0, n)), np.zeros(0)) if A is None else (A, b)
        Am = np.vstack([G, A])
        lo = np.concatenate([np.full(G.shape[0], -np.inf), b])
        hi = np.concatenate([h if G.shape[0] else np.zeros(0), b])
        lb = np.full(n, -np.inf) if lb is None else lb
        ub = np.full(n, np.inf) if ub is None else ub
        ws = work.get((n, Am.shape[0]))
        if ws is None:
            ws = work[(n, Am.shape[0])] = ActiveSetWorkspace(n, Am.shape[0])
        ws.reset()
        status, _ = solve_dense(
            np.ascontiguousarray(P), np.ascontiguousarray(q), lb, ub, np.ascontiguousarray(Am),
            lo, hi, ws.x, ws.wsf, ws.ws_k, ws.ws_s, 1e-9, 1000,
        )  # fmt: skip
        solution = Solution(problem)
        solution.found = status == SOLVED
        solution.x = ws.x.copy() if solution.found else None
        return solution

    solve_function[ACTIVE_SET_QPSOLVERS] = solve_problem
    if ACTIVE_SET_QPSOLVERS not in available_solvers:
        available_solvers.append(ACTIVE_SET_QPSOLVERS)
        dense_solvers.append(ACTIVE_SET_QPSOLVERS)


def pink_ticks(ticks: int, solver: str) -> tuple[np.ndarray, np.ndarray]:
    """Tick times (s) of pink's ``solve_ik`` and its commands."""
    import pink
    import pinocchio as pin
    from pink.tasks import FrameTask

    model = pin.buildSampleModelManipulator()  # six revolute joints
    data = model.createData()
    conf = pink.Configuration(model, data, pin.neutral(model))
    task = FrameTask("effector_body", position_cost=1.0, orientation_cost=0.1)
    target = conf.get_transform_frame_to_world("effector_body").copy()
    target.translation[0] += 0.05
    task.set_target(target)
    out, commands = np.empty(ticks), []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # qpsolvers' dense-to-sparse conversion notice
        for k in range(ticks):
            t0 = time.perf_counter()
            v = pink.solve_ik(conf, [task], DT, solver=solver)
            out[k] = time.perf_counter() - t0
            commands.append(v)
            conf.integrate_inplace(v, DT)
    return out, np.array(commands)


def _row(label: str, t: np.ndarray, its: np.ndarray | None, fallbacks: int | None) -> str:
    us = t * 1e6
    stats = (np.median(us), np.percentile(us, 99), np.percentile(us, 99.9), us.max())
    text = f"  {label:34s}" + "".join(f" {v:9.1f}" for v in stats)
    text += f" {stats[2] / stats[0]:8.2f}"
    if its is not None:
        text += f" {int(np.max(its)):8d} {fallbacks:6d}"
    return text


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=5000)
    ap.add_argument("--episodes", type=int, default=8)
    args = ap.parse_args()
    register_active_set()
    rrc_circle("osqp", 200)  # compile the numba kernels and warm the caches
    rrc_circle("daqp", 200)
    rrc_circle("active-set", 200)
    pink_ticks(50, ACTIVE_SET_QPSOLVERS)
    load0 = os.getloadavg()
    rows = []
    names = ("median", "p99", "p99.9", "max", "p99.9/med")
    header = f"  {'':34s}" + "".join(f" {c:>9s}" for c in names[:4]) + f" {names[4]:>8s}"
    medians = {}
    first: dict[str, tuple[np.ndarray, float]] = {}
    recorded: list = []  # the default backend's circle ticks, replayed below
    loop = np.empty(0)
    for workload in ("circle", "steps"):
        rows.append(f"{workload}: tick time, microseconds")
        rows.append(header + f" {'max it':>8s} {'fallb':>6s}")
        for solver, label in (
            (None, "RRC, default backend"),
            ("osqp", "RRC, OSQP"),
            ("daqp", "RRC, DAQP"),
            ("active-set", "RRC, active-set (fused tick)"),
        ):
            if workload == "circle":
                record = recorded if solver is None else None
                t, its, fb = rrc_circle(solver, args.ticks, record)
                t, its = t[len(t) // 20 :], its[len(its) // 20 :]  # drop the start-up transient
                if solver is None:
                    loop = t
            else:
                t, its, fb = rrc_steps(solver, args.episodes)
                first[label] = t[::STEP_TICKS], float(np.median(t))
            medians[(workload, solver)] = float(np.median(t))
            rows.append(_row(label, t, its, fb))
    rows.append(
        "first tick of each step episode (a controller just built with warmup=, from rest):"
        " microseconds"
    )
    for label, (t0, med) in first.items():
        rows.append(
            f"  {label:34s} median {1e6 * np.median(t0):7.1f}  max {1e6 * t0.max():7.1f}"
            f"  (median / the workload's median {np.median(t0) / med:4.2f})"
        )
    replay, same = rrc_replay(recorded)
    replay = replay[len(replay) // 20 :]
    rows.append(
        "circle, default backend: the closed loop against the same ticks replayed with nothing"
        " between them (the simulation's forward kinematics evicts the kernel from the caches)"
    )
    us = [1e6 * np.median(loop), 1e6 * np.median(replay)]
    us += [1e6 * np.percentile(loop, 99.9), 1e6 * np.percentile(replay, 99.9)]
    rows.append(
        f"  closed loop median {us[0]:.1f} us, replayed {us[1]:.1f} us"
        f" (p99.9 {us[2]:.1f} / {us[3]:.1f}); the same commands: {same}"
    )
    rows.append("pink solve_ik (6-joint arm, one FrameTask), microseconds")
    rows.append(header)
    commands = {}
    for solver in ("osqp", "daqp", ACTIVE_SET_QPSOLVERS):
        t, commands[solver] = pink_ticks(max(args.ticks // 5, 200), solver)
        medians[("pink", solver)] = float(np.median(t))
        rows.append(_row(f"pink, {solver}", t, None, None))
    load1 = os.getloadavg()
    print(f"load average {load0[0]:.2f} -> {load1[0]:.2f} on {os.cpu_count()} cores")
    print("\n".join(rows))
    same = np.max(np.abs(commands[ACTIVE_SET_QPSOLVERS] - commands["daqp"]))
    print(f"  pink's commands with {ACTIVE_SET_QPSOLVERS} against DAQP: max |dv| {same:.1e}")
    print("pink / screwplan median ratio, same QP solver (active-set: pink through qpsolvers)")
    pairs = (("osqp", "osqp"), ("daqp", "daqp"), (ACTIVE_SET_QPSOLVERS, "active-set"))
    for solver, ours in pairs:
        ratios = [medians[("pink", solver)] / medians[(w, ours)] for w in ("circle", "steps")]
        print(f"  {solver:34s} circle {ratios[0]:5.1f} x   steps {ratios[1]:5.1f} x")
    print("pink / screwplan median ratio, pink's solver against our default backend")
    for solver, _ in pairs:
        ratios = [medians[("pink", solver)] / medians[(w, None)] for w in ("circle", "steps")]
        print(f"  {solver:34s} circle {ratios[0]:5.1f} x   steps {ratios[1]:5.1f} x")


if __name__ == "__main__":
    main()
