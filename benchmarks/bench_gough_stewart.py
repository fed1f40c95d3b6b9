"""Speed of the Gough-Stewart model.

Run ``python benchmarks/bench_gough_stewart.py [--quick]``. Prints the median and 90th
percentile (microseconds) of single calls -- IK, closed-form Jacobians, the fast ``evaluate``
path with and without margin gradients, the Limb-machinery Jacobians, forward kinematics from a
nearby guess -- and, for batches of 10^5 poses, the median time per batch and poses per second
of IK and of IK plus forward margin. A plain CasADi Function computing IK, J_x and the forward
margin is timed in the same run for comparison.

The machine is shared: every figure is a median over repeats; rerun when it looks off.
"""

from __future__ import annotations

import argparse

import casadi as ca
import numpy as np
from _timing import per_batch, per_call

from screwkin.jacobian import parallel_jacobians
from screwkin.manipulators.gough_stewart.model import GoughStewart
from screwkin.pose import Pose, exp_so3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repeats")
    args = parser.parse_args()
    n_single = 300 if args.quick else 3000
    n_batch = 3 if args.quick else 11
    batch = 100_000

    g = GoughStewart.symmetric()
    rng = np.random.default_rng(0)
    pose = Pose.from_rotvec([0.01, -0.02, 0.26], [0.05, 0.1, -0.2])
    q = g.inverse_kinematics(pose)
    guesses = [
        Pose(pose.position + 0.005 * rng.normal(size=3), exp_so3(0.02 * rng.normal(size=3)))
        for _ in range(16)
    ]
    guesses = [Pose(gu.position, gu.rotation @ pose.rotation) for gu in guesses]
    it = iter(range(10**9))

    p_sym, R_sym = ca.SX.sym("p", 3), ca.SX.sym("R", 3, 3)
    spose = Pose(p_sym, R_sym)
    f_ref = ca.Function(
        "gs_ref",
        [p_sym, R_sym],
        [g.inverse_kinematics(spose), g.jacobians(spose)[0], g.forward_margin(spose)],
    )

    single = {
        "inverse_kinematics(pose)": lambda: g.inverse_kinematics(pose),
        "jacobians(pose) closed form": lambda: g.jacobians(pose),
        "forward_margin(pose)": lambda: g.forward_margin(pose),
        "evaluate(pose)": lambda: g.evaluate(pose),
        "evaluate(pose, gradients=True)": lambda: g.evaluate(pose, gradients=True),
        "CasADi Function (q, Jx, margin)": lambda: f_ref(pose.position, pose.rotation),
        "parallel_jacobians(limbs(pose))": lambda: parallel_jacobians(g.limbs(pose)),
        "forward_kinematics, nearby guess": lambda: g.forward_kinematics(q, guesses[next(it) % 16]),
    }
    print(f"Gough-Stewart, single calls ({n_single} each): median / p90, microseconds")
    for name, fn in single.items():
        n = n_single // 10 if "limbs" in name else n_single
        t = per_call(fn, n, warmup=50)
        print(f"  {name:<36s} {np.median(t):9.1f} / {np.percentile(t, 90):9.1f}")

    P = np.array([0.0, 0.0, 0.25]) + rng.uniform(-0.05, 0.05, (batch, 3))
    poses = Pose(P, exp_so3(rng.uniform(-0.3, 0.3, (batch, 3))))
    batched = {
        "inverse_kinematics": lambda: g.inverse_kinematics(poses),
        "inverse_kinematics + forward_margin": lambda: (
            g.inverse_kinematics(poses),
            g.forward_margin(poses),
        ),
        "jacobians": lambda: g.jacobians(poses),
    }
    print(f"Gough-Stewart, batches of {batch} poses ({n_batch} repeats): median")
    for name, fn in batched.items():
        t = float(np.median(per_batch(fn, n_batch)))
        print(f"  {name:<36s} {t * 1e3:9.1f} ms  {batch / t / 1e6:6.2f} M poses/s")

    t = per_call(lambda: g.forward_kinematics_all(q, n_starts=100, seed=1), 3, warmup=1)
    print(f"forward_kinematics_all(n_starts=100): median {np.median(t) / 1e3:.0f} ms")


if __name__ == "__main__":
    main()
