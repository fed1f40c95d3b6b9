"""Tick time of the QP resolved-rate controller, with OSQP and DAQP, against pink's solve_ik.

A tick is one ``ResolvedRateController.step``: the model's kinematics (``evaluate`` with margin
gradients), the QP assembly and the solve. The controller runs in closed loop on the
Tsai-Tahmasebi robot (forward kinematics between ticks, not timed) tracking a 1 cm circle at
1 Hz with feedforward, with travel, velocity, acceleration, foot speed/acceleration limits and the
singularity barrier. pink's ``solve_ik`` (one ``FrameTask``, the same OSQP backend through
qpsolvers) runs on pinocchio's six-joint sample manipulator in the same process.

Run: ``python benchmarks/bench_rrc.py [--ticks N] [--repeats R]``. Prints median and 99th
percentile per solver (medians over the repeats) and the pink / screwplan ratio. The machine
is shared: repeat and read medians.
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


def rrc_ticks(solver: str, ticks: int) -> np.ndarray:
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
    ctrl = ResolvedRateController(model, limits, SingularityMargin(0.2, 0.05), DT, solver=solver)
    refs = [_reference(k) for k in range(ticks)]
    pose = HOME
    out = np.empty(ticks)
    for k in range(ticks):
        target, ff = refs[k]
        t0 = time.perf_counter()
        u = ctrl.step(q, pose, target, ff)
        out[k] = time.perf_counter() - t0
        q = q + DT * u
        pose = model.forward_kinematics(q, pose)
    return out


def pink_ticks(ticks: int) -> np.ndarray:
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
    out = np.empty(ticks)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # qpsolvers' dense-to-sparse conversion notice
        for k in range(ticks):
            t0 = time.perf_counter()
            v = pink.solve_ik(conf, [task], DT, solver="osqp")
            out[k] = time.perf_counter() - t0
            conf.integrate_inplace(v, DT)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=5000)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    rrc_ticks("osqp", 200)  # compile the numba kernels and warm the caches
    rrc_ticks("daqp", 200)
    results: dict[str, list[tuple[float, float]]] = {"osqp": [], "daqp": [], "pink": []}
    for _ in range(args.repeats):
        for name in ("osqp", "daqp", "pink"):
            t = pink_ticks(args.ticks // 5) if name == "pink" else rrc_ticks(name, args.ticks)
            t = t[len(t) // 20 :]  # drop the first 5 % (start-up transient)
            results[name].append((np.median(t) * 1e6, np.percentile(t, 99) * 1e6))
    load = os.getloadavg()
    print(f"tick times over {args.repeats} repeats (median of the repeats), microseconds")
    print(f"  (load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} on {os.cpu_count()} cores)")
    med = {}
    for name, label in (
        ("osqp", "screwplan RRC, OSQP"),
        ("daqp", "screwplan RRC, DAQP"),
        ("pink", "pink solve_ik, OSQP (6-joint arm)"),
    ):
        m = float(np.median([r[0] for r in results[name]]))
        p99 = float(np.median([r[1] for r in results[name]]))
        med[name] = m
        print(f"  {label:36s} median {m:8.1f}   p99 {p99:8.1f}")
    print(f"  pink / screwplan (OSQP) ratio: {med['pink'] / med['osqp']:.1f} x")
    print(f"  pink / screwplan (DAQP) ratio: {med['pink'] / med['daqp']:.1f} x")
    print(f"  target: OSQP median <= 40 us: {'met' if med['osqp'] <= 40 else 'NOT met'}")


if __name__ == "__main__":
    main()
