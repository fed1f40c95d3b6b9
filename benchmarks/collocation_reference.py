"""A fine-grid direct-collocation reference for rest-to-rest minimum-time motions.

Independent of :mod:`planner.trajopt` (its knots of pose, twist and twist rate, its Hermite
interpolation, refinement and stretch): the motion is stated in motor coordinates and the pose
is tied to them only through the model's own symbolic inverse kinematics (the loop closures
solved for the feet), so this transcription shares no code with the planner's beyond the model.

Transcription
-------------
``N`` equal intervals of free length ``h = T / N``; on interval ``k`` every motor moves with a
constant acceleration ``a_k`` (an exact double integrator, no quadrature error):

.. math::

    q_{k+1} = q_k + h\\,\\dot q_k + \\tfrac{h^2}{2} a_k, \\qquad
    \\dot q_{k+1} = \\dot q_k + h\\,a_k, \\qquad \\dot q_0 = \\dot q_N = 0,

with ``|qdot_kj| <= v_j`` at the grid points (velocity is linear on an interval, so this holds
between them too), ``|a_kj| <= a_j``, ``lower_j <= q_kj <= upper_j``, and at every grid point a
platform pose ``(p_k, r_k)`` (``R_k = exp([r_k]x) R_0``) with the loop closures
``q_k = IK(p_k, R_k)``, every per-limb inverse margin ``>= margin.inverse``, the forward margin
``>= margin.forward`` and (a :class:`~screwkin.manipulators.base.LimbReach` robot) every reach
argument ``>= 0``. Minimise ``T``. Velocities and accelerations are scaled by their limits,
``T`` by the bang-bang bound, so every variable is of order one.

Several initial guesses (each a path timed by a cubic time law ``s = 3 tau^2 - 2 tau^3`` slow
enough for the limits): the straight pose path, the straight motor-space line (forward kinematics
along it), and the pose path lifted by ``dz sin(pi s)`` for a few ``dz``. IPOPT solves from each;
the fastest solution is kept.

The result is checked afresh: the exact piecewise-quadratic ``q(t)`` is sampled between the grid
points (``dense`` per interval), the pose found there by forward kinematics from the neighbouring
grid pose, and the smallest margins of the dense motion are reported (they may dip below the
bounds between grid points by the discretisation error).

Run: ``python benchmarks/collocation_reference.py [--case lift_and_tilt cross_over bend]
[--intervals 300]``.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from planner.limits import MotorLimits, SingularityMargin  # noqa: E402
from screwkin import Pose  # noqa: E402
from screwkin.errors import ScrewkinError  # noqa: E402
from screwkin.manipulators.base import LimbReach, ParallelManipulator  # noqa: E402
from screwkin.manipulators.tsai_tahmasebi.model import TsaiTahmasebi  # noqa: E402
from screwkin.pose import exp_so3, log_so3  # noqa: E402

__all__ = [
    "CASES",
    "Case",
    "Reference",
    "bang_bang_bound",
    "bend_case",
    "solve_reference",
]

#: Lifts ``dz`` (m) of the detour guesses.
LIFTS = (0.02, 0.04)


@dataclass(frozen=True)
class Case:
    """A rest-to-rest problem: model, end poses, motor limits and singularity margin."""

    name: str
    model: ParallelManipulator
    start: Pose
    goal: Pose
    limits: MotorLimits
    margin: SingularityMargin


@dataclass(frozen=True)
class Reference:
    """The collocation reference of one case.

    Attributes
    ----------
    duration
        The fastest ``T`` found, s.
    guess
        The initial guess it came from.
    durations
        ``T`` (s) per guess that solved; a guess whose solve failed maps to its IPOPT status.
    times, q, qdot, acc
        Grid times (s), motor positions (m) and velocities (m/s) at the ``N + 1`` grid points,
        accelerations (m/s^2) on the ``N`` intervals.
    positions, rotvecs
        The grid poses (``R_k = exp([r_k]x) R_0``).
    dense_inverse, dense_forward
        Smallest inverse and forward margin of the dense motion (FK between grid points).
    dense_gap
        Largest distance (m) between the FK pose at an interval's end and the next grid pose.
    solve_time
        Total IPOPT wall time over the guesses, s.
    """

    duration: float
    guess: str
    durations: dict[str, float | str]
    times: np.ndarray
    q: np.ndarray
    qdot: np.ndarray
    acc: np.ndarray
    positions: np.ndarray
    rotvecs: np.ndarray
    dense_inverse: float
    dense_forward: float
    dense_gap: float
    solve_time: float = field(default=0.0)


def bang_bang_bound(case: Case) -> float:
    """``max_j T_j`` (s): the bang-bang time of the slowest motor (a lower bound on ``T``)."""
    q0 = np.asarray(case.model.inverse_kinematics(case.start), dtype=float).reshape(-1)
    q1 = np.asarray(case.model.inverse_kinematics(case.goal), dtype=float).reshape(-1)
    d = np.abs(q1 - q0)
    v, a = case.limits.velocity, case.limits.acceleration
    return float(np.max(np.where(d <= v**2 / a, 2.0 * np.sqrt(d / a), d / v + v / a)))


def _point_function(case: Case) -> ca.Function:
    """``(p, r, q) -> [q - IK(p, R); margins - bounds; reach]`` at one grid point."""
    model = case.model
    p, r, q = ca.SX.sym("p", 3), ca.SX.sym("r", 3), ca.SX.sym("q", model.n_motors)
    pose = Pose(p, ca.mtimes(exp_so3(r), ca.DM(case.start.rotation)))
    rows = [q - model.inverse_kinematics(pose)]
    rows.append(model.inverse_margins(pose) - case.margin.inverse)
    rows.append(model.forward_margin(pose) - case.margin.forward)
    if isinstance(model, LimbReach):
        rows.append(model.reach_arguments(pose))
    return ca.Function("point", [p, r, q], [ca.vertcat(*rows)])


def _paths(case: Case, n: int) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Guess paths as ``n`` positions and rotation vectors (relative to the start)."""
    s = np.linspace(0.0, 1.0, n)
    p0, p1 = case.start.position, case.goal.position
    d = log_so3(case.goal.rotation @ case.start.rotation.T)
    line_p = p0 + s[:, None] * (p1 - p0)
    line_r = s[:, None] * d
    out = {"pose_line": (line_p, line_r)}
    model = case.model
    q0 = np.asarray(model.inverse_kinematics(case.start), dtype=float)
    q1 = np.asarray(model.inverse_kinematics(case.goal), dtype=float)
    poses = [case.start]
    try:
        for si in s[1:]:
            poses.append(model.forward_kinematics(q0 + si * (q1 - q0), poses[-1]))
        if np.allclose(poses[-1].position, p1, atol=1e-7):
            out["motor_line"] = (
                np.array([x.position for x in poses]),
                np.array([log_so3(x.rotation @ case.start.rotation.T) for x in poses]),
            )
    except (ScrewkinError, ValueError):  # the FK leaves the line: no motor-line guess
        pass
    for dz in LIFTS:
        lifted = line_p.copy()
        lifted[:, 2] += dz * np.sin(np.pi * s)
        out[f"lifted_{dz * 100:.0f}cm"] = (lifted, line_r)
    return out


def _timed(
    case: Case, p: np.ndarray, r: np.ndarray, n: int
) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    """``T``, ``q``, ``qdot`` at the grid and ``a`` on the intervals, of the path ``(p, r)`` (at
    ``n + 1`` uniform ``s``) timed by ``s = 3 tau^2 - 2 tau^3`` slow enough for the limits."""
    model = case.model
    q = np.array(
        [
            np.asarray(model.inverse_kinematics(Pose(pi, exp_so3(ri) @ case.start.rotation)))
            for pi, ri in zip(p, r, strict=True)
        ]
    )
    tau = np.linspace(0.0, 1.0, n + 1)
    s = 3 * tau**2 - 2 * tau**3
    ds, dds = 6 * tau - 6 * tau**2, 6 - 12 * tau
    grid = np.linspace(0.0, 1.0, len(q))
    Q = np.array([np.interp(s, grid, q[:, j]) for j in range(q.shape[1])]).T
    dQ = np.gradient(Q, s, axis=0, edge_order=2)
    ddQ = np.gradient(dQ, s, axis=0, edge_order=2)
    vel = dQ * ds[:, None]
    acc = ddQ * ds[:, None] ** 2 + dQ * dds[:, None]
    T = max(
        float(np.max(np.abs(vel) / case.limits.velocity)),
        float(np.sqrt(np.max(np.abs(acc) / case.limits.acceleration))),
    )
    qdot = vel / T
    qdot[0] = qdot[-1] = 0.0
    a = np.diff(qdot, axis=0) / (T / n)
    return T, Q, qdot, a


def solve_reference(
    case: Case, intervals: int = 300, guesses: tuple[str, ...] | None = None, dense: int = 4
) -> Reference:
    """Solve the collocation NLP from every guess and keep the fastest solution.

    Parameters
    ----------
    case
        The problem.
    intervals
        ``N``, the number of grid intervals.
    guesses
        Names of the guesses to use (default: all of :func:`_paths`).
    dense
        Samples per interval of the fresh margin check.

    Raises
    ------
    RuntimeError
        When IPOPT fails from every guess.
    """
    model, lim, N = case.model, case.limits, intervals
    m = model.n_motors
    bound = bang_bang_bound(case)
    point = _point_function(case).map(N + 1)
    P, Rv, Q = ca.MX.sym("p", 3, N + 1), ca.MX.sym("r", 3, N + 1), ca.MX.sym("q", m, N + 1)
    V, A = ca.MX.sym("v", m, N + 1), ca.MX.sym("a", m, N)
    tau = ca.MX.sym("T")
    vel = np.broadcast_to(np.asarray(lim.velocity, dtype=float), (m,)).copy()
    accel = np.broadcast_to(np.asarray(lim.acceleration, dtype=float), (m,)).copy()
    vmax, amax = ca.DM(vel), ca.DM(accel)
    T = tau * bound
    h = T / N
    qd = V * ca.repmat(vmax, 1, N + 1)
    acc = A * ca.repmat(amax, 1, N)
    dyn_q = Q[:, 1:] - Q[:, :-1] - h * qd[:, :-1] - 0.5 * h**2 * acc
    dyn_v = qd[:, 1:] - qd[:, :-1] - h * acc
    pts = point(P, Rv, Q)
    g = ca.vertcat(ca.vec(dyn_q), ca.vec(dyn_v / ca.repmat(vmax, 1, N)), ca.vec(pts))
    x = ca.vertcat(ca.vec(P), ca.vec(Rv), ca.vec(Q), ca.vec(V), ca.vec(A), tau)
    n_pt = pts.shape[0]
    lbg = np.concatenate([np.zeros(2 * m * N), np.tile(_point_lower(case, n_pt), N + 1)])
    ubg = np.concatenate([np.zeros(2 * m * N), np.tile(_point_upper(case, n_pt), N + 1)])
    solver = ca.nlpsol(
        "collocation",
        "ipopt",
        {"x": x, "f": tau, "g": g},
        {
            "expand": True,
            "print_time": False,
            "show_eval_warnings": False,
            "ipopt": {"print_level": 0, "max_iter": 3000, "tol": 1e-9, "sb": "yes"},
        },
    )
    lbx, ubx = _variable_bounds(case, N, m)
    durations: dict[str, float | str] = {}
    best: tuple[float, str, np.ndarray] | None = None
    solve_time = 0.0
    paths = _paths(case, N + 1)
    for name, (p, r) in paths.items():
        if guesses is not None and name not in guesses:
            continue
        Tg, qg, vg, ag = _timed(case, p, r, N)
        x0 = np.concatenate(
            [
                p.T.reshape(-1, order="F"),
                r.T.reshape(-1, order="F"),
                qg.T.reshape(-1, order="F"),
                (vg / vel).T.reshape(-1, order="F"),
                np.clip(ag / accel, -1, 1).T.reshape(-1, order="F"),
                [Tg / bound],
            ]
        )
        t0 = time.perf_counter()
        sol = solver(x0=np.clip(x0, lbx, ubx), lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
        solve_time += time.perf_counter() - t0
        status = solver.stats()["return_status"]
        if status not in ("Solve_Succeeded", "Solved_To_Acceptable_Level"):
            durations[name] = status
            continue
        xs = np.asarray(sol["x"]).reshape(-1)
        Tn = float(xs[-1]) * bound
        durations[name] = Tn
        if best is None or Tn < best[0]:
            best = (Tn, name, xs)
    if best is None:
        raise RuntimeError(f"the collocation NLP failed from every guess: {durations}")
    Tn, name, xs = best
    n3, nm = 3 * (N + 1), m * (N + 1)
    pos = xs[:n3].reshape(N + 1, 3)
    rot = xs[n3 : 2 * n3].reshape(N + 1, 3)
    q = xs[2 * n3 : 2 * n3 + nm].reshape(N + 1, m)
    qdot = xs[2 * n3 + nm : 2 * n3 + 2 * nm].reshape(N + 1, m) * vel
    acc_ = xs[2 * n3 + 2 * nm : -1].reshape(N, m) * accel
    times = np.linspace(0.0, Tn, N + 1)
    inv, fwd, gap = _dense_margins(case, times, q, qdot, acc_, pos, rot, dense)
    return Reference(Tn, name, durations, times, q, qdot, acc_, pos, rot, inv, fwd, gap, solve_time)


def _point_lower(case: Case, n_pt: int) -> np.ndarray:
    m = case.model.n_motors
    return np.concatenate([np.zeros(m), np.zeros(n_pt - m)])


def _point_upper(case: Case, n_pt: int) -> np.ndarray:
    m = case.model.n_motors
    return np.concatenate([np.zeros(m), np.full(n_pt - m, np.inf)])


def _variable_bounds(case: Case, N: int, m: int) -> tuple[np.ndarray, np.ndarray]:
    """Bounds: end poses fixed, travel on ``q``, ``|v| <= 1`` (scaled), ends at rest,
    ``|a| <= 1`` (scaled), ``T`` at least the bound."""
    lim = case.limits
    big = 10.0
    pl, pu = np.full((N + 1, 3), -big), np.full((N + 1, 3), big)
    pl[0] = pu[0] = case.start.position
    pl[-1] = pu[-1] = case.goal.position
    rl, ru = np.full((N + 1, 3), -np.pi), np.full((N + 1, 3), np.pi)
    rl[0] = ru[0] = 0.0
    rl[-1] = ru[-1] = log_so3(case.goal.rotation @ case.start.rotation.T)
    ql = np.tile(np.broadcast_to(lim.lower, (m,)), (N + 1, 1))
    qu = np.tile(np.broadcast_to(lim.upper, (m,)), (N + 1, 1))
    ql, qu = np.maximum(ql, -big), np.minimum(qu, big)
    vl, vu = -np.ones((N + 1, m)), np.ones((N + 1, m))
    vl[0] = vu[0] = vl[-1] = vu[-1] = 0.0
    al, au = -np.ones((N, m)), np.ones((N, m))
    lbx = np.concatenate([x.reshape(-1) for x in (pl, rl, ql, vl, al)] + [[0.5]])
    ubx = np.concatenate([x.reshape(-1) for x in (pu, ru, qu, vu, au)] + [[100.0]])
    return lbx, ubx


def _dense_margins(
    case: Case,
    times: np.ndarray,
    q: np.ndarray,
    qdot: np.ndarray,
    acc: np.ndarray,
    pos: np.ndarray,
    rot: np.ndarray,
    dense: int,
) -> tuple[float, float, float]:
    """Smallest inverse and forward margins of the exact ``q(t)``, by FK between grid points
    (continued from each grid pose), and the largest distance (m) between the FK pose at the end
    of an interval and the next grid pose (zero to the solver's tolerance when the motion stays
    in one assembly mode)."""
    model = case.model
    h = times[1] - times[0]
    inv, fwd, gap = np.inf, np.inf, 0.0
    for k in range(len(times) - 1):
        pose = Pose(pos[k], exp_so3(rot[k]) @ case.start.rotation)
        for f in np.linspace(0.0, 1.0, dense + 1)[1:]:
            t = f * h
            qt = q[k] + t * qdot[k] + 0.5 * t**2 * acc[k]
            pose = model.forward_kinematics(qt, pose)
            inv = min(inv, float(np.min(model.inverse_margins(pose))))
            fwd = min(fwd, float(model.forward_margin(pose)))
        gap = max(gap, float(np.linalg.norm(pose.position - pos[k + 1])))
    return inv, fwd, gap


def _tsai(pos: list[float], rotvec: list[float]) -> Pose:
    return Pose.from_rotvec(np.array(pos), np.array(rotvec))


def bend_case() -> Case:
    """The shipped ``scenarios/bend_around_singularity.toml``, loaded by the app's loader."""
    from planner.app.scenario import load_scenario

    sc = load_scenario(ROOT / "scenarios" / "bend_around_singularity.toml")
    return Case(
        "bend",
        sc.build_model(),
        sc.task.start.to_pose(),
        sc.task.goal.to_pose(),
        sc.limits,
        sc.margin,
    )


def _issue_cases() -> dict[str, Case]:
    model = TsaiTahmasebi.symmetric(platform_radius=0.1, limb_length=0.25)
    limits = MotorLimits(velocity=0.5, acceleration=2.0)
    margin = SingularityMargin(inverse=0.2, forward=0.05)
    return {
        "lift_and_tilt": Case(
            "lift_and_tilt",
            model,
            _tsai([0.0, 0.0, 0.17], [0.0, 0.0, 0.0]),
            _tsai([0.03, -0.02, 0.21], [0.15, -0.1, 0.3]),
            limits,
            margin,
        ),
        "cross_over": Case(
            "cross_over",
            model,
            _tsai([-0.04, 0.03, 0.2], [0.1, 0.1, -0.3]),
            _tsai([0.04, -0.03, 0.19], [-0.1, -0.05, 0.3]),
            limits,
            margin,
        ),
    }


#: Cases by name (built on first use: the bend case loads the scenario file).
CASES = ("lift_and_tilt", "cross_over", "bend")


def case(name: str) -> Case:
    """The case ``name`` of :data:`CASES`."""
    return bend_case() if name == "bend" else _issue_cases()[name]


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", nargs="*", default=list(CASES), choices=CASES)
    ap.add_argument("--intervals", type=int, default=300)
    args = ap.parse_args(argv)
    print(
        f"{'case':>14} {'N':>4} {'T s':>8} {'bound s':>8} {'T/bound':>8} {'guess':>12} "
        f"{'dense inv':>9} {'dense fwd':>9} {'gap m':>8} {'solve s':>8}  per guess"
    )
    for name in args.case:
        c = case(name)
        ref = solve_reference(c, args.intervals)
        bound = bang_bang_bound(c)
        per = ", ".join(
            f"{k}={v:.4f}" if isinstance(v, float) else f"{k}={v}" for k, v in ref.durations.items()
        )
        print(
            f"{name:>14} {args.intervals:>4} {ref.duration:>8.4f} {bound:>8.4f} "
            f"{ref.duration / bound:>8.5f} {ref.guess:>12} {ref.dense_inverse:>9.4f} "
            f"{ref.dense_forward:>9.4f} {ref.dense_gap:>8.1e} {ref.solve_time:>8.1f}  {per}"
        )


if __name__ == "__main__":
    main()
