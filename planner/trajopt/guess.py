"""Initial points of the free-path NLP: straight min-jerk segments, warm starts, resampling."""

from __future__ import annotations

import numpy as np

from screwkin.errors import ScrewkinError
from screwkin.pose import Pose, exp_so3, log_so3

from ..errors import InvalidArgumentError
from ..trajectory.result import KnotTrajectory
from .problem import TrajectoryProblem, rotvec
from .stats import PlannedTrajectory
from .transcription import GridStructure, Transcription

__all__ = ["initial_point", "resample", "straight_guess"]


def _min_jerk(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``s, ds/dtau, d2s/dtau2`` of ``10 tau^3 - 15 tau^4 + 6 tau^5``."""
    s = tau**3 * (10 - 15 * tau + 6 * tau**2)
    ds = 30 * tau**2 * (1 - tau) ** 2
    dds = 60 * tau * (1 - tau) * (1 - 2 * tau)
    return s, ds, dds


def _segment_duration(problem: TrajectoryProblem, a: Pose, b: Pose) -> float:
    """Shortest duration of the min-jerk straight segment ``a -> b`` that holds the limits."""
    model, lim = problem.model, problem.limits
    tau = np.linspace(0.0, 1.0, 201)
    s, _, _ = _min_jerk(tau)
    delta = log_so3(b.rotation @ a.rotation.T)
    poses = Pose(
        a.position + s[:, None] * (b.position - a.position),
        exp_so3(s[:, None] * delta) @ a.rotation,
    )
    try:
        q = np.asarray(model.inverse_kinematics(poses), dtype=float)
    except ScrewkinError:
        span = np.linalg.norm(b.position - a.position) + 0.1 * np.linalg.norm(delta)
        return float(max(2.0 * span / lim.velocity.min(), 0.1))
    dq = np.gradient(q, tau, axis=0, edge_order=2)
    ddq = np.gradient(dq, tau, axis=0, edge_order=2)
    T = np.max(np.abs(dq).max(axis=0) / lim.velocity)
    T = max(T, np.sqrt(np.max(np.abs(ddq).max(axis=0) / lim.acceleration)))
    if lim.jerk is not None:
        dddq = np.gradient(ddq, tau, axis=0, edge_order=2)
        T = max(T, np.cbrt(np.max(np.abs(dddq).max(axis=0) / lim.jerk)))
    n_feet = q.shape[1] // 2
    if lim.foot_speed is not None:
        sp = np.linalg.norm(dq.reshape(-1, n_feet, 2), axis=-1).max(axis=0)
        T = max(T, np.max(sp / lim.foot_speed))
    if lim.foot_acceleration is not None:
        ac = np.linalg.norm(ddq.reshape(-1, n_feet, 2), axis=-1).max(axis=0)
        T = max(T, np.sqrt(np.max(ac / lim.foot_acceleration)))
    return float(max(1.1 * T, 1e-2))


def straight_guess(tr: Transcription, problem: TrajectoryProblem, fractions: np.ndarray):
    """Rest-to-rest min-jerk straight segments between consecutive poses (stops at waypoints)."""
    st = tr.structure
    states = np.zeros((st.n_knots, 18))
    durations = np.array(
        [
            _segment_duration(problem, problem.poses[j], problem.poses[j + 1])
            for j in range(st.n_phases)
        ]
    )
    if problem.duration is not None:
        durations *= problem.duration / durations.sum()
    R0 = problem.poses[0].rotation
    for j in range(st.n_phases):
        a, b = problem.poses[j], problem.poses[j + 1]
        T = durations[j]
        k0, k1 = st.phase_knots[j], st.phase_knots[j + 1]
        tau = np.concatenate([[0.0], np.cumsum(fractions[k0:k1])])
        tau[-1] = 1.0
        s, ds, dds = _min_jerk(tau)
        delta = log_so3(b.rotation @ a.rotation.T)
        dp = b.position - a.position
        R = exp_so3(s[:, None] * delta) @ a.rotation
        rows = slice(k0, k1 + 1)
        states[rows, 0:3] = a.position + s[:, None] * dp
        states[rows, 3:6] = log_so3(R @ R0.T)
        direction = np.concatenate([delta, dp])
        states[rows, 6:12] = (ds / T)[:, None] * direction
        states[rows, 12:18] = (dds / T**2)[:, None] * direction
    mu = np.array([problem.margin.inverse, problem.margin.forward])
    return tr.pack(states, durations, mu)


def initial_point(
    tr: Transcription,
    problem: TrajectoryProblem,
    fractions: np.ndarray,
    warm_start: PlannedTrajectory | None,
) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray] | None]:
    """The first iterate (and multipliers when warm-starting on the same grid)."""
    if warm_start is None:
        return straight_guess(tr, problem, fractions), None
    if not isinstance(warm_start, PlannedTrajectory):
        raise InvalidArgumentError("warm_start", "expected a previous result of plan_trajectory")
    structure, old_fractions, sol = warm_start._raw
    old = warm_start.problem
    same = (
        structure == tr.structure
        and np.allclose(old_fractions, fractions)
        and warm_start.model is problem.model
        and len(old.poses) == len(problem.poses)
    )
    if not same:
        return resample(tr, problem, fractions, warm_start, structure, None), None
    states, durations, mu = tr.unpack(sol.x)
    states = states.copy()
    # Move the old solution towards the new fixed poses: each phase's displacement of its end
    # poses is blended linearly in time.
    st = tr.structure
    for j in range(st.n_phases):
        k0, k1 = st.phase_knots[j], st.phase_knots[j + 1]
        tau = np.concatenate([[0.0], np.cumsum(fractions[k0:k1])])
        tau[-1] = 1.0
        d0p = problem.poses[j].position - old.poses[j].position
        d1p = problem.poses[j + 1].position - old.poses[j + 1].position
        d0r = rotvec(problem, problem.poses[j]) - rotvec(old, old.poses[j])
        d1r = rotvec(problem, problem.poses[j + 1]) - rotvec(old, old.poses[j + 1])
        states[k0 : k1 + 1, 0:3] += (1 - tau)[:, None] * d0p + tau[:, None] * d1p
        states[k0 : k1 + 1, 3:6] += (1 - tau)[:, None] * d0r + tau[:, None] * d1r
    x0 = tr.pack(states, durations, mu)
    return x0, (sol.lam_x, sol.lam_g)


def resample(
    tr: Transcription,
    problem: TrajectoryProblem,
    fractions: np.ndarray,
    traj: KnotTrajectory,
    old_struct: GridStructure,
    mu: np.ndarray | None,
) -> np.ndarray:
    """Initial point on a new grid from a trajectory (its durations scaled per phase)."""
    st = tr.structure
    old_times = traj.knot_times
    T_total = traj.duration
    scale = problem.duration / T_total if problem.duration is not None else 1.0
    durations = np.empty(st.n_phases)
    if old_struct.n_phases == st.n_phases:
        pk = old_struct.phase_knots
        durations[:] = [old_times[pk[j + 1]] - old_times[pk[j]] for j in range(st.n_phases)]
    else:
        durations[:] = T_total / st.n_phases
    times = []
    start = 0.0
    for j in range(st.n_phases):
        k0, k1 = st.phase_knots[j], st.phase_knots[j + 1]
        tau = np.concatenate([[0.0], np.cumsum(fractions[k0:k1])])
        local = start + durations[j] * tau
        times.append(local if j == 0 else local[1:])
        start += durations[j]
    t = np.clip(np.concatenate(times), 0.0, T_total)
    poses = traj.pose_at(t)
    states = np.zeros((st.n_knots, 18))
    states[:, 0:3] = poses.position
    states[:, 3:6] = log_so3(poses.rotation @ problem.poses[0].rotation.T)
    states[:, 6:12] = traj.twist_at(t) / scale
    states[:, 12:18] = traj.twist_rate_at(t) / scale**2
    if mu is None:
        mu = np.array([problem.margin.inverse, problem.margin.forward])
    return tr.pack(states, durations * scale, mu)
