"""Speed of the Tsai-Tahmasebi fast path against a plain CasADi Function call.

Run ``python benchmarks/bench_tsai_tahmasebi.py [--quick]``. Prints, per case, the median and
99th percentile of single calls (microseconds) and the ratio of the median to the median of a
CasADi Function that computes the same quantities, measured in the same run. Targets:

* ``m.evaluate(pose)``: J_x, J_q, q, inverse and forward margins in at most 10 us median;
* ``m.evaluate(pose, gradients=True)``: the same plus the 4x6 margin gradients (QP tick budget
  ~40 us for everything);
* batch IK + margins: at least 1e6 poses per second on one core;
* ``m.forward_kinematics(q, guess)`` from a nearby guess: at most 50 us median.

The machine is shared: every figure is a median over repeats; rerun when it looks off.
"""

from __future__ import annotations

import argparse
import time

import casadi as ca
import numpy as np
from _timing import per_batch, per_call

from screwkin.manipulators.tsai_tahmasebi import _compiled as _tt_fast
from screwkin.manipulators.tsai_tahmasebi.model import TsaiTahmasebi
from screwkin.pose import Pose, exp_so3
from screwkin.workspace import workspace_volume


def casadi_state_function(model: TsaiTahmasebi) -> ca.Function:
    """``(p, R) -> (q, Jx, Jq, m_inv, m_fwd)`` from the reference symbolic path."""
    p = ca.SX.sym("p", 3)
    R = ca.SX.sym("R", 3, 3)
    pose = Pose(p, R)
    g = model.limb_geometry(pose)
    Jx, Jq = model.jacobians(pose, g)
    return ca.Function(
        "tt_state",
        [p, R],
        [
            model.inverse_kinematics(pose),
            Jx,
            Jq,
            model.inverse_margins(pose, g),
            model.forward_margin(pose, g),
        ],
    )


def casadi_margins_function(model: TsaiTahmasebi) -> ca.Function:
    """``(p, R) -> (q, m_inv, m_fwd)`` (the batch quantities)."""
    p = ca.SX.sym("p", 3)
    R = ca.SX.sym("R", 3, 3)
    pose = Pose(p, R)
    g = model.limb_geometry(pose)
    return ca.Function(
        "tt_margins",
        [p, R],
        [
            model.inverse_kinematics(pose),
            model.inverse_margins(pose, g),
            model.forward_margin(pose, g),
        ],
    )


def random_poses(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Poses around the home pose (10 cm above the base, tilts up to ~0.3 rad)."""
    P = np.array([0.0, 0.0, 0.17]) + rng.uniform(-0.05, 0.05, size=(n, 3))
    R = exp_so3(rng.uniform(-0.3, 0.3, size=(n, 3)))
    return P, np.ascontiguousarray(R)


def row(name: str, t: np.ndarray, base: float | None, target: str) -> None:
    med, p99 = np.median(t), np.percentile(t, 99)
    ratio = f"{med / base:8.3f}" if base else "       -"
    print(f"{name:<44s} {med:9.2f} {p99:9.2f} {ratio}   {target}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer samples")
    args = ap.parse_args()
    n = 3000 if args.quick else 20000
    n_batch = 200_000 if args.quick else 1_000_000

    m = TsaiTahmasebi.symmetric(platform_radius=0.1, limb_length=0.25)
    rng = np.random.default_rng(0)
    pose = Pose(np.array([0.01, 0.02, 0.18]), exp_so3(np.array([0.1, 0.05, 0.2])))
    p, R = pose.position, pose.rotation
    g = _tt_fast.geometry(m)

    f_state = casadi_state_function(m)
    f_grad = m.margin_functions().gradients
    f_state(p, R)
    f_grad(p, R)

    print(f"{'case':<44s} {'median':>9s} {'p99':>9s} {'/casadi':>8s}   target")
    print(f"{'(single calls, microseconds)':<44s}")
    t_ca = per_call(lambda: f_state(p, R), n)
    base = float(np.median(t_ca))
    row("casadi Function (q, Jx, Jq, margins)", t_ca, base, "reference ~30 us")
    t_cag = per_call(lambda: (f_state(p, R), f_grad(p, R)), n)
    base_g = float(np.median(t_cag))
    row("casadi Functions (+ margin gradients)", t_cag, base_g, "")
    row("m.evaluate(pose)", per_call(lambda: m.evaluate(pose), n), base, "<= 10 us")
    row(
        "m.evaluate(pose, gradients=True)",
        per_call(lambda: m.evaluate(pose, gradients=True), n),
        base_g,
        "QP tick ~40 us in all",
    )
    row(
        "raw kernel evaluate_pose",
        per_call(lambda: _tt_fast.evaluate_pose(p, R, g, False), n),
        base,
        "",
    )
    row(
        "raw kernel evaluate_pose (+ gradients)",
        per_call(lambda: _tt_fast.evaluate_pose(p, R, g, True), n),
        base_g,
        "",
    )
    row("Pose(p, R) construction (validated)", per_call(lambda: Pose(p, R), n), base, "")
    row(
        "Pose + m.evaluate(pose, gradients=True)",
        per_call(lambda: m.evaluate(Pose(p, R), gradients=True), n),
        base_g,
        "",
    )

    # forward kinematics from a nearby guess (1 mm, ~0.6 deg away)
    q = m.evaluate(pose).q
    guess = Pose(p + 1e-3, exp_so3(np.array([0.01, 0.0, 0.0])) @ R)
    t_fk = per_call(lambda: m.forward_kinematics(q, guess), n)
    row("m.forward_kinematics(q, guess)", t_fk, base, "<= 50 us")
    t_fk_ref = per_call(lambda: m.forward_kinematics(q, guess, fast=False), max(n // 50, 100), 10)
    row("  reference (numpy) forward_kinematics", t_fk_ref, base, "")

    # batch IK + margins
    P, RB = random_poses(n_batch, rng)
    out = m.evaluate_batch(P, RB)
    rate = n_batch / np.median(per_batch(lambda: m.evaluate_batch(P, RB), 5, warmup=0))
    n_ca = 20_000
    f_marg = casadi_margins_function(m).map(n_ca)
    Pc = P[:n_ca].T.copy()
    Rc = np.concatenate(list(RB[:n_ca]), axis=1)
    rate_ca = n_ca / np.median(per_batch(lambda: f_marg(Pc, Rc), 3))
    print()
    print(f"batch IK + margins, {n_batch} poses ({out.reachable.mean():.0%} reachable):")
    print(f"  m.evaluate_batch          {rate / 1e6:8.2f} M poses/s   (target >= 1 M/s)")
    print(
        f"  casadi Function.map       {rate_ca / 1e6:8.2f} M poses/s   ratio {rate / rate_ca:.1f}x"
    )

    k = 60 if args.quick else 100
    axis = np.linspace(-0.15, 0.15, k)
    heights = np.linspace(0.05, 0.3, k)
    workspace_volume(m, axis[:2], axis[:2], heights[:2], R)
    t0 = time.perf_counter()
    vol = workspace_volume(m, axis, axis, heights, R, motor_bounds=(-0.3, 0.3))
    dt = time.perf_counter() - t0
    print(
        f"  workspace_volume {k}^3 grid  {k**3 / dt / 1e6:8.2f} M poses/s   "
        f"(reachable {vol.measure() * 1e3:.3f} L, free(0.2, 0.05) "
        f"{vol.free_measure((0.2, 0.05)) * 1e3:.3f} L)"
    )


if __name__ == "__main__":
    main()
