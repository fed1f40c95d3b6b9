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


def _start_blend(problem: TrajectoryProblem, tau: np.ndarray, T: float) -> np.ndarray:
    """The state offsets ``(len(tau), 18)`` that take a first phase from the start's twist
    ``xi_0`` and twist rate ``a_0`` (zero when free) to the rest-to-rest segment.

    The offset ``d(t) = T xi_0 H_1(tau) + T^2 a_0 H_2(tau)``, ``tau = t / T``, with the quintic
    Hermite bases ``H_1 = tau (1 - tau)^3 (1 + 3 tau)`` (unit slope at 0) and
    ``H_2 = tau^2 (1 - tau)^3 / 2`` (unit curvature at 0), vanishes with its first two
    derivatives at the phase's end, so the blended guess brakes from the moving start; the
    rotation offset is added to the exponential coordinates (first order in the rotation).
    """
    xi0 = problem.start_twist
    a0 = problem.fixed_start_rate
    a0 = np.zeros(6) if a0 is None else a0
    u = 1.0 - tau
    h1, h2 = tau * u**3 * (1 + 3 * tau), tau**2 * u**3 / 2
    dh1 = 1 - 18 * tau**2 + 32 * tau**3 - 15 * tau**4
    ddh1 = -36 * tau + 96 * tau**2 - 60 * tau**3
    dh2 = tau * u**2 * (2 - 5 * tau) / 2
    ddh2 = (2 - 18 * tau + 36 * tau**2 - 20 * tau**3) / 2
    d = T * np.outer(h1, xi0) + T**2 * np.outer(h2, a0)
    dd = np.outer(dh1, xi0) + T * np.outer(dh2, a0)
    ddd = np.outer(ddh1, xi0) / T + np.outer(ddh2, a0)
    out = np.zeros((len(tau), 18))
    out[:, 0:3], out[:, 3:6] = d[:, 3:6], d[:, 0:3]
    out[:, 6:12], out[:, 12:18] = dd, ddd
    return out


def straight_guess(tr: Transcription, problem: TrajectoryProblem, fractions: np.ndarray):
    """Min-jerk straight segments between consecutive poses (rest at the waypoints), the first
    blended from a moving start (:func:`_start_blend`)."""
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
        if j == 0 and problem.moving_start:
            states[rows] += _start_blend(problem, tau, T)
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
