"""Reference motions of a rest-to-rest problem: the bang-bang bound and the timed straight lines.

For one phase from rest to rest under per-motor velocity ``v_j`` and acceleration ``a_j``
limits no motion can move motor ``j`` by ``dq_j`` faster than its bang-bang time

.. math::

    T_j = 2\\sqrt{|dq_j| / a_j} \\ \\text{if}\\ |dq_j| \\le v_j^2 / a_j,
    \\qquad T_j = |dq_j| / v_j + v_j / a_j \\ \\text{otherwise},

so ``max_j T_j`` (:func:`bang_bang_bound`) is a lower bound on the duration of every plan, and
it is attained by the straight line in motor space timed by its slowest motor whenever that
line keeps every path limit (margins, travel, reach, platform bounds).

:func:`straight_lines` times two paths between the same poses with
:func:`~planner.topp.time_optimal_along_path` (TOPP): the straight pose path (linear position,
geodesic orientation) and the straight motor-space line (poses by forward kinematics along
``q(s) = q_0 + s (q_1 - q_0)``, each solve started from the previous pose). Those that keep
every path limit serve as initial guesses of the NLP (:func:`timed_guess`) and as the yardstick
a plan must not be slower than: :meth:`TimedLine.as_knots` gives a timed line as the knot
trajectory the planner returns when the line is faster than the NLP's solution and holds every
limit on the dense check.

Where a margin or a platform bound blocks both lines (the straight path passes near the singular
set), :func:`detour_lines` times detours instead: the pose path lifted by
``dz sin(pi s)`` (:data:`LIFTS`), away from the forward singular set below the platform; they
are starts only (no yardstick).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from screwkin.dynamics import GRAVITY
from screwkin.errors import ScrewkinError
from screwkin.pose import Pose, exp_so3, log_so3

from ..errors import PlannerError
from ..topp import time_optimal_along_path
from ..trajectory.path import stack_poses
from ..trajectory.result import KnotTrajectory, StateEvaluator, Trajectory
from .model_rows import ManifoldConstraint, Reach
from .problem import TrajectoryProblem
from .transcription import Transcription

__all__ = [
    "TimedLine",
    "bang_bang_bound",
    "detour_lines",
    "double_integrator_time",
    "straight_lines",
    "timed_guess",
]

#: Path samples of the straight lines (uniform in ``s``).
LINE_SAMPLES = 101

#: Lifts ``dz`` (m) of the detour starts: the pose path raised by ``dz sin(pi s)``.
LIFTS = (0.02, 0.04)

#: Half-width of the ramp that replaces a step of the path acceleration at a gridpoint of a
#: TOPP timing in :meth:`TimedLine.as_knots`, as a fraction of the shorter neighbouring interval.
RAMP_FRACTION = 1e-3


@dataclass(frozen=True)
class TimedLine:
    """A straight path between the start and the goal, timed by TOPP.

    Attributes
    ----------
    name
        ``"pose_line"`` (straight in SE(3)) or ``"motor_line"`` (straight in motor space).
    trajectory
        The TOPP-timed :class:`~planner.trajectory.result.PathTrajectory`.
    """

    name: str
    trajectory: Trajectory

    @property
    def duration(self) -> float:
        """Duration of the timed line, s."""
        return self.trajectory.duration

    def as_knots(self, evaluator: StateEvaluator | None = None) -> KnotTrajectory:
        """The timed line as a quintic :class:`~planner.trajectory.result.KnotTrajectory` of
        the same duration.

        TOPP's timing has a constant path acceleration ``sddot`` on each grid interval, so the
        twist rate ``xi(s) sddot + xi'(s) sdot^2`` steps at the gridpoints. Each interior
        gridpoint ``t_i`` becomes two knots ``t_i -+ eps_i`` (``eps_i`` = :data:`RAMP_FRACTION`
        of the shorter neighbouring interval) holding the line's pose, twist and one-sided twist
        rate there: the segments between them are the line to the Hermite interpolation error
        (the path is smooth inside an interval), and the step becomes a ramp of width
        ``2 eps_i``. The knots are exact states of the line, so the trajectory starts and ends
        at rest where the line does. ``evaluator``: the faster state evaluation of its samples
        (:class:`~planner.trajectory.result.KnotTrajectory`; the planner's compiled knot
        kinematics).
        """
        traj = self.trajectory
        grid = traj.knot_times
        dt = np.diff(grid)
        eps = RAMP_FRACTION * np.minimum(dt[:-1], dt[1:])
        inner = np.column_stack([grid[1:-1] - eps, grid[1:-1] + eps]).reshape(-1)
        t = np.concatenate([[0.0], inner, [traj.duration]])
        sample = traj.sample(t)
        return KnotTrajectory(
            traj.model, t, sample.poses, sample.twists, sample.twist_rates, evaluator=evaluator
        )


def rest_to_rest(problem: TrajectoryProblem) -> bool:
    """One phase, free duration, a time objective: the case the bound and the lines serve."""
    return problem.n_phases == 1 and problem.duration is None and problem.weights[0] > 0


def bang_bang_bound(
    problem: TrajectoryProblem, evaluator: StateEvaluator | None = None
) -> float | None:
    """``max_j T_j`` (s) of a single phase ending at rest, or ``None`` with waypoints.

    From rest ``T_j`` is the formula of the module docstring; from a moving start (motor
    velocities ``qdot_0 = M xi_0``) it is :func:`double_integrator_time`. With ``evaluator``
    (a plan's compiled knot kinematics, :attr:`~planner.trajectory.result.KnotTrajectory.
    evaluator`) the motor coordinates at the start and the goal and the start's motor
    velocities come from one call of it instead of the model's inverse kinematics and
    Jacobians (a replan's bound).
    """
    if problem.n_phases != 1:
        return None
    model, lim = problem.model, problem.limits
    v, a = np.asarray(lim.velocity, dtype=float), np.asarray(lim.acceleration, dtype=float)
    ends = None if evaluator is None else _evaluated_ends(problem, evaluator)
    if ends is None:
        q1 = np.asarray(model.inverse_kinematics(problem.poses[1]), dtype=float).reshape(-1)
        q0, qd0 = problem.start_motors
    else:
        q0, qd0, q1 = ends
    if problem.moving_start:
        return float(double_integrator_time(q1 - q0, qd0, v, a).max())
    d = np.abs(q1 - q0)
    T = np.where(d <= v**2 / a, 2.0 * np.sqrt(d / a), d / v + v / a)
    return float(T.max())


def _evaluated_ends(
    problem: TrajectoryProblem, evaluator: StateEvaluator
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """``(q_0, qdot_0, q_1)`` of a single phase by one call of ``evaluator`` at the start (its
    twist) and the goal (at rest), or ``None`` where it cannot evaluate them."""
    a, b = problem.poses[0], problem.poses[-1]
    poses = Pose(np.stack([a.position, b.position]), np.stack([a.rotation, b.rotation]))
    twists = np.stack([problem.start_twist, np.zeros(6)])
    out = evaluator(poses, twists, np.zeros((2, 6)))
    if out is None:
        return None
    q, qdot = out[0], out[1]
    return q[0], qdot[0], q[1]


def double_integrator_time(
    d: np.ndarray, v0: np.ndarray, v_max: np.ndarray, a_max: np.ndarray
) -> np.ndarray:
    """Least time to move ``x'' = u``, ``|u| <= a_max``, ``|x'| <= v_max`` by ``d`` from
    velocity ``v0`` (``|v0| <= v_max``) to rest, per component (s).

    The optimum is bang-bang: accelerate with sign ``sigma = sign(d - v0 |v0| / (2 a))`` (the
    target lies beyond the stopping point), then brake at ``-sigma a``; its peak speed is
    ``w = sqrt(sigma a d + v0^2 / 2)``, ``T = (2 w - sigma v0) / a``; when ``w > v_max`` a cruise
    at ``v_max`` covers the rest: ``T = (2 v_max - sigma v0) / a + (sigma d - (2 v_max^2 -
    v0^2) / (2 a)) / v_max``.
    """
    d, v0 = np.asarray(d, dtype=float), np.asarray(v0, dtype=float)
    v, a = np.broadcast_to(v_max, d.shape), np.broadcast_to(a_max, d.shape)
    sigma = np.sign(d - v0 * np.abs(v0) / (2 * a))
    sigma = np.where(sigma == 0, 1.0, sigma)
    w = np.sqrt(np.maximum(sigma * a * d + v0**2 / 2, 0.0))
    bang = (2 * w - sigma * v0) / a
    cruise = (2 * v - sigma * v0) / a + (sigma * d - (2 * v**2 - v0**2) / (2 * a)) / v
    return np.where(w <= v, bang, cruise)


def pose_line(a: Pose, b: Pose, n: int = LINE_SAMPLES) -> Pose:
    """``n`` poses of the straight pose path ``a -> b`` (linear position, geodesic rotation)."""
    s = np.linspace(0.0, 1.0, n)
    d = log_so3(b.rotation @ a.rotation.T)
    return Pose(
        a.position + s[:, None] * (b.position - a.position), exp_so3(s[:, None] * d) @ a.rotation
    )


def lifted_line(a: Pose, b: Pose, dz: float, n: int = LINE_SAMPLES) -> Pose:
    """The straight pose path ``a -> b`` with its position raised by ``dz sin(pi s)`` (m)."""
    line = pose_line(a, b, n)
    lift = np.zeros((n, 3))
    lift[:, 2] = dz * np.sin(np.pi * np.linspace(0.0, 1.0, n))
    return Pose(line.position + lift, line.rotation)


def motor_line(problem: TrajectoryProblem, n: int = LINE_SAMPLES) -> Pose:
    """``n`` poses along the straight motor-space line, by forward kinematics from the start.

    Raises
    ------
    ScrewkinError
        When the forward kinematics fails along the line or does not end at the goal (the
        line leaves the start's assembly mode).
    """
    model = problem.model
    a, b = problem.poses
    q0 = np.asarray(model.inverse_kinematics(a), dtype=float).reshape(-1)
    q1 = np.asarray(model.inverse_kinematics(b), dtype=float).reshape(-1)
    poses = [a]
    for s in np.linspace(0.0, 1.0, n)[1:-1]:
        poses.append(model.forward_kinematics(q0 + s * (q1 - q0), poses[-1]))
    end = model.forward_kinematics(q1, poses[-1])
    if not (
        np.allclose(end.position, b.position, atol=1e-7)
        and np.allclose(end.rotation, b.rotation, atol=1e-7)
    ):
        raise ScrewkinError("the motor-space line does not end at the goal pose")
    poses.append(b)
    return stack_poses(poses)


def straight_lines(problem: TrajectoryProblem, tolerance: float = 1e-3) -> list[TimedLine]:
    """The TOPP-timed straight pose path and motor-space line that keep every path limit.

    A line on which a path limit breaks (TOPP raises, or the model's own rows -- reach, a
    lower-mobility robot's constraints -- exceed ``tolerance`` at 1 kHz), the forward kinematics
    fails, or a limit TOPP cannot hold (a jerk limit) is left out; the list may be empty.
    """
    if problem.n_phases != 1 or problem.limits.jerk is not None:
        return []
    start, goal = problem.poses
    paths = {
        "pose_line": lambda: pose_line(start, goal),
        "motor_line": lambda: motor_line(problem),
    }
    return _timed_paths(problem, paths, tolerance)


def detour_lines(problem: TrajectoryProblem, tolerance: float = 1e-3) -> list[TimedLine]:
    """The TOPP-timed lifted detours (:data:`LIFTS`, named ``"lifted_<dz in mm>mm"``) that keep
    every path limit, as :func:`straight_lines` keeps its lines."""
    if problem.n_phases != 1 or problem.limits.jerk is not None:
        return []
    start, goal = problem.poses
    paths = {
        f"lifted_{1e3 * dz:.0f}mm": (lambda dz=dz: lifted_line(start, goal, dz)) for dz in LIFTS
    }
    return _timed_paths(problem, paths, tolerance)


def _timed_paths(
    problem: TrajectoryProblem, paths: Mapping[str, Callable[..., Pose]], tolerance: float
) -> list[TimedLine]:
    """TOPP's timing of each path (built on demand) that keeps every path limit."""
    out = []
    extra = [i for i in problem.limit_set.items if isinstance(i, (Reach, ManifoldConstraint))]
    for name, build in paths.items():
        try:
            d = problem.limit_set.dynamics
            timed = time_optimal_along_path(
                problem.model, build(), problem.limits, problem.margin, bounds=problem.bounds,
                inertia=None if d is None else d.inertia,
                gravity=GRAVITY if d is None else d.gravity,
                carriage_mass=None if d is None else d.carriage_mass,
            )  # fmt: skip
        except (PlannerError, ScrewkinError, ValueError):
            continue
        if extra:
            sample = timed.sample_at_rate(1000.0)
            cols = [v for i in extra for v in i.excess(problem.model, sample).values()]
            if any(float(v.max()) > tolerance for v in cols):
                continue
        out.append(TimedLine(name, timed))
    return out


def timed_guess(
    tr: Transcription, problem: TrajectoryProblem, fractions: np.ndarray, traj: Trajectory
) -> np.ndarray:
    """The NLP's initial point from a timed trajectory of one phase (its own duration).

    Poses and twists are sampled at the knot times of the grid; the twist rates are central
    differences of the twist (``1e-5`` of the duration).
    """
    T = traj.duration
    tau = np.concatenate([[0.0], np.cumsum(fractions)])
    tau[-1] = 1.0
    t = T * tau
    poses = traj.pose_at(t)
    twists = traj.twist_at(t)
    dt = 1e-5 * T
    plus = traj.twist_at(np.clip(t + dt, 0.0, T))
    minus = traj.twist_at(np.clip(t - dt, 0.0, T))
    span = np.clip(t + dt, 0.0, T) - np.clip(t - dt, 0.0, T)
    states = np.zeros((tr.structure.n_knots, 18))
    states[:, 0:3] = poses.position
    states[:, 3:6] = log_so3(poses.rotation @ problem.poses[0].rotation.T)
    states[:, 6:12] = twists
    states[:, 12:18] = (plus - minus) / span[:, None]
    mu = np.array([problem.margin.inverse, problem.margin.forward])
    return tr.pack(states, np.array([T]), mu)
