"""Run a scenario: plan (or time a fixed path), check, track in closed loop, analyse.

The functions here are what ``screwplan`` calls; they are plain library functions so that a
script can run a scenario the same way. Plotting and file writing stay in :mod:`planner.app.cli`.

Stages
------
* :func:`plan_scenario`: :func:`planner.trajopt.plan.plan_trajectory` for point-to-point and
  waypoint tasks, :func:`planner.topp.toppath.time_optimal_along_path` for fixed paths; then the
  trajectory is resampled once at ``CHECK_RATE`` through the inverse kinematics and its peaks,
  margins and limit violations measured on that sample (:class:`PlanOutcome`; for a planned
  trajectory the planner's own check at that rate is reused).
* :func:`track_scenario`: :class:`planner.control.rrc.ResolvedRateController` in closed loop with
the
  robot (:func:`planner.control.simulate.simulate`) following the planned trajectory
  (:class:`TrackOutcome`).
* :func:`analyze_scenario`: singularity and workspace maps of the robot on an x-y slice at the
  start pose's height and orientation (:class:`AnalysisOutcome`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from screwkin import Pose

from ..errors import PlannerError
from .report import ScenarioResult
from .scenario import Scenario

__all__ = [
    "CHECK_RATE",
    "AnalysisOutcome",
    "PlanOutcome",
    "SingularityMap",
    "TrackOutcome",
    "TrackingError",
    "analyze_scenario",
    "controller_for",
    "plan_scenario",
    "result_of",
    "singularity_map",
    "track_scenario",
]


class TrackingError(PlannerError):
    """The closed-loop simulation stopped early (e.g. forward kinematics failed)."""


#: Rate (Hz) at which trajectories are resampled to measure peaks, margins and violations.
CHECK_RATE = 1000.0
#: Relative slack of that check (the planner's own between-knot tolerance).
CHECK_TOLERANCE = 1e-3


@dataclass
class PlanOutcome:
    """A planned (or timed) trajectory and its measured figures.

    Attributes
    ----------
    trajectory
        The :class:`~planner.trajectory.result.Trajectory`.
    solve_time
        Wall time of the planner call, s.
    sample
        The trajectory resampled at :data:`CHECK_RATE`
        (:class:`~planner.trajectory.result.TrajectorySample`).
    violations
        Limits broken on the resampling (empty when all hold).
    active_constraints
        Constraint families the planner reports as binding (free-path planner only).
    """

    trajectory: Any
    solve_time: float
    sample: Any
    violations: list[str] = field(default_factory=list)
    active_constraints: tuple[str, ...] = ()


@dataclass
class TrackOutcome:
    """The closed-loop run: ``times`` (s), position and orientation errors (m, rad), tick times
    (s), true motor positions, hard-limit violations of the true motion, the simulator's own
    :class:`~planner.control.simulate.SimulationResult` (``raw``) and the per-tick
    :class:`~planner.app.tracklog.TickLog` (``log``: measured and target poses, commands, QP
    statuses, active rows)."""

    times: np.ndarray
    position_error: np.ndarray
    orientation_error: np.ndarray
    tick_times: np.ndarray
    q: np.ndarray
    violations: list[str] = field(default_factory=list)
    raw: Any = None
    log: Any = None


@dataclass
class AnalysisOutcome:
    """Maps on an x-y grid at fixed height and orientation.

    ``x``, ``y`` ``(nx,)``, ``(ny,)`` m; ``reachable``, ``free`` (reachable and both margins
    above their bounds) ``(ny, nx)`` bool; ``inverse_margin``, ``forward_margin`` ``(ny, nx)``;
    ``height`` (m) and ``rotvec`` (rad) of the slice; ``reachable_area`` and ``free_area``
    (m^2); ``free_fraction`` of the grid.
    """

    x: np.ndarray
    y: np.ndarray
    height: float
    rotvec: np.ndarray
    reachable: np.ndarray
    free: np.ndarray
    inverse_margin: np.ndarray
    forward_margin: np.ndarray
    reachable_area: float = 0.0
    free_area: float = 0.0

    @property
    def free_fraction(self) -> float:
        """Fraction of the grid that is reachable and singularity-free."""
        return float(self.free.mean())


@dataclass
class SingularityMap:
    """Margins over platform height and tilt (about the base x axis) at the start's x-y.

    ``tilt`` ``(nt,)`` rad, ``height`` ``(nz,)`` m; ``reachable``, ``inverse_margin``,
    ``forward_margin`` ``(nz, nt)``. For the Tsai-Tahmasebi robot the margins do not change
    with x-y translation or yaw about z (the feet follow), so this map shows all of its
    singular set that matters for a level-yaw task.
    """

    tilt: np.ndarray
    height: np.ndarray
    reachable: np.ndarray
    inverse_margin: np.ndarray
    forward_margin: np.ndarray


# --------------------------------------------------------------------------------------------


def plan_scenario(scenario: Scenario, model: Any = None) -> PlanOutcome:
    """Plan the scenario's task and measure the result.

    Raises
    ------
    PlannerError
        :class:`~planner.errors.InfeasibleProblemError` or
        :class:`~planner.errors.LimitViolationError` from the planner.
    screwkin.errors.ScrewkinError
        On a kinematic failure along the way.
    """
    model = scenario.build_model() if model is None else model
    task = scenario.task
    t0 = time.perf_counter()
    active: tuple[str, ...] = ()
    if task.kind == "fixed_path":
        from ..topp.toppath import time_optimal_along_path

        poses = task.path.poses(scenario.robot.size)
        payload = scenario.payload
        traj = time_optimal_along_path(
            model,
            poses,
            scenario.limits,
            scenario.margin,
            **({} if payload is None else _dynamics_keywords(payload)),
        )
    else:
        from ..trajopt.plan import plan_trajectory

        _refuse_forces(scenario, model, "plan")
        p = scenario.planner
        traj = plan_trajectory(
            model,
            task.start.to_pose(),
            task.goal.to_pose(),
            limits=scenario.limits,
            margin=scenario.margin,
            knots=max(p.knots, 3 * (len(task.waypoints) + 1) + 1),
            waypoints=[w.to_pose() for w in task.waypoints],
            objective=p.weights(),
            duration=p.duration,
            bounds=scenario.bounds,
        )
        active = tuple(getattr(getattr(traj, "stats", None), "active_constraints", ()))
    solve_time = time.perf_counter() - t0
    sample = traj.sample_at_rate(CHECK_RATE)
    from ..trajectory.verification import check_trajectory

    # One resampling for the figures and the check; a planned trajectory's own final check
    # (same rate, tolerance and limits) is reused by check_trajectory instead.
    check = check_trajectory(
        traj,
        scenario.limits,
        scenario.margin,
        scenario.bounds,
        CHECK_RATE,
        CHECK_TOLERANCE,
        sample=sample,
        dynamics=scenario.payload,
    )
    return PlanOutcome(traj, solve_time, sample, list(check.broken), active)


def _dynamics_keywords(payload: Any) -> dict[str, Any]:
    """The planners' ``inertia=``, ``gravity=``, ``carriage_mass=`` of a scenario's payload."""
    return dict(
        inertia=payload.inertia, gravity=payload.gravity, carriage_mass=payload.carriage_mass
    )


def _refuse_forces(scenario: Scenario, model: Any, formulation: Any) -> None:
    """Raise :class:`~planner.errors.UnsupportedLimitError` for a force limit that
    ``formulation`` does not lower (the free-path planner and the controller do not yet): it
    is never dropped silently."""
    if not scenario.limits.has_force:
        return
    from ..limits import ForceLimit, LimitSet

    limits = LimitSet.build(
        model, scenario.limits, scenario.margin, scenario.bounds, dynamics=scenario.payload
    )
    for item in limits:
        if isinstance(item, ForceLimit):
            item.ensure_supported(model, formulation)


def controller_for(scenario: Scenario, model: Any) -> Any:
    """The :class:`~planner.control.rrc.ResolvedRateController` of the scenario's
    ``[controller]``."""
    from ..control.rrc import ControllerGains, ResolvedRateController

    _refuse_forces(scenario, model, "control")
    c = scenario.controller
    return ResolvedRateController(
        model,
        scenario.limits,
        scenario.margin,
        dt=1.0 / c.rate,
        solver=c.solver,
        gains=ControllerGains(
            position=c.position_gain, orientation=c.orientation_gain, barrier=c.barrier_gain
        ),
        motor_lag=c.motor_lag,
    )


def track_scenario(scenario: Scenario, plan: PlanOutcome, model: Any = None) -> TrackOutcome:
    """Track the planned trajectory with the QP resolved-rate controller in closed loop."""
    from ..control.simulate import simulate
    from .tracklog import TickRecorder

    model = scenario.build_model() if model is None else model
    c = scenario.controller
    controller = TickRecorder(controller_for(scenario, model))
    result = simulate(
        model,
        controller,
        plan.trajectory,
        duration=float(plan.trajectory.duration) + c.settle,
        motor_lag=c.motor_lag,
        noise=(c.noise_position, c.noise_orientation),
        seed=c.seed,
    )
    if result.failure is not None:
        raise TrackingError(result.failure)
    return _track_outcome(result, controller.log)


def _track_outcome(result: Any, log: Any = None) -> TrackOutcome:
    return TrackOutcome(
        log=log,
        violations=list(result.violations),
        times=np.asarray(result.times, dtype=float),
        position_error=np.asarray(result.position_error, dtype=float),
        orientation_error=np.asarray(result.orientation_error, dtype=float),
        tick_times=np.asarray(result.tick_times, dtype=float),
        q=np.asarray(result.q, dtype=float),
        raw=result,
    )


def analyze_scenario(
    scenario: Scenario, model: Any = None, resolution: int = 121
) -> AnalysisOutcome:
    """Reachable and singularity-free maps on an x-y slice through the start pose.

    The slice is ``resolution x resolution`` cells spanning ``+-reach`` about the start position
    (1.5 x the platform size plus the limb length for Tsai-Tahmasebi, the largest leg length for
    Gough-Stewart), at the start's height and orientation. A cell is reachable when every limb
    reaches it within the motor travel limits (:func:`screwkin.workspace.workspace_slice` for
    models with a batch evaluation), and free when it is reachable and both margins hold.
    """
    from screwkin.workspace import BatchKinematicModel, cell_widths, workspace_slice

    model = scenario.build_model() if model is None else model
    start = scenario.task.start
    reach = _reach(scenario)
    x = start.position[0] + np.linspace(-reach, reach, resolution)
    y = start.position[1] + np.linspace(-reach, reach, resolution)
    height = float(start.position[2])
    R = Pose.from_rotvec(start.position, start.rotvec).rotation
    m = scenario.margin
    if isinstance(model, BatchKinematicModel):
        w = workspace_slice(model, x, y, height, R, motor_bounds=scenario.limits)
        reachable, free = w.reachable.T, w.free(m).T  # (ny, nx) for plotting
        inv, fwd = w.inverse_margin.T, w.forward_margin.T
        areas = (w.measure(), w.free_measure(m))
    else:
        X, Y = np.meshgrid(x, y)
        P = np.stack([X.ravel(), Y.ravel(), np.full(X.size, height)], axis=1)
        inv, fwd, ok = _margins_on_grid(model, P, R)
        q = _ik_on_grid(model, P, R, ok)
        ok &= np.all((q >= scenario.limits.lower) & (q <= scenario.limits.upper), axis=1)
        inv, fwd = np.where(ok, inv, 0.0), np.where(ok, fwd, 0.0)
        shape = X.shape
        reachable = ok.reshape(shape)
        free = (ok & (inv >= m.inverse) & (fwd >= m.forward) & (inv > 0) & (fwd > 0)).reshape(shape)
        inv, fwd = inv.reshape(shape), fwd.reshape(shape)
        cell = np.outer(cell_widths(y), cell_widths(x))
        areas = (float(cell[reachable].sum()), float(cell[free].sum()))
    return AnalysisOutcome(
        x=x,
        y=y,
        height=height,
        rotvec=start.rotvec,
        reachable=reachable,
        free=free,
        inverse_margin=inv,
        forward_margin=fwd,
        reachable_area=areas[0],
        free_area=areas[1],
    )


def singularity_map(
    scenario: Scenario, model: Any = None, resolution: int = 121, max_tilt: float = np.pi / 4
) -> SingularityMap:
    """Margins on a height x tilt grid (tilt about the base x axis, up to ``max_tilt`` rad)."""
    model = scenario.build_model() if model is None else model
    start = scenario.task.start
    robot = scenario.robot
    if robot.model == "tsai_tahmasebi":
        top = robot.limb_length if robot.limb_lengths is None else float(max(robot.limb_lengths))
        heights = np.linspace(0.05 * top, top, resolution)
    else:
        z0 = float(start.position[2])
        heights = np.linspace(0.5 * z0, 1.5 * z0, resolution)
    tilts = np.linspace(-max_tilt, max_tilt, resolution)
    Z, T = np.meshgrid(heights, tilts, indexing="ij")
    P = np.stack([np.full(Z.size, start.position[0]), np.full(Z.size, start.position[1])], 1)
    P = np.concatenate([P, Z.reshape(-1, 1)], axis=1)
    rotvecs = np.zeros((Z.size, 3))
    rotvecs[:, 0] = T.ravel()
    R = Pose.from_rotvec(P, rotvecs).rotation
    inv, fwd, ok = _margins_on_grid(model, P, R)
    shape = Z.shape
    return SingularityMap(
        tilt=tilts,
        height=heights,
        reachable=ok.reshape(shape),
        inverse_margin=np.where(ok, inv, 0.0).reshape(shape),
        forward_margin=np.where(ok, fwd, 0.0).reshape(shape),
    )


def _reach(scenario: Scenario) -> float:
    robot = scenario.robot
    if robot.model == "tsai_tahmasebi":
        lengths = robot.limb_length if robot.limb_lengths is None else max(robot.limb_lengths)
        return 1.5 * (robot.size + lengths)
    upper = scenario.limits.upper
    span = float(np.max(upper[np.isfinite(upper)])) if np.isfinite(upper).any() else 0.5
    return 1.0 * span


def _margins_on_grid(model: Any, P: np.ndarray, R: np.ndarray):
    """Smallest inverse margin, forward margin and reachability of poses ``(N, 3)`` at ``R``."""
    from screwkin.errors import ScrewkinError

    batch = getattr(model, "evaluate_batch", None)
    if batch is not None:
        b = batch(P, R)
        return b.inverse_margin, b.forward_margin, np.asarray(b.reachable, dtype=bool)
    Rs = np.broadcast_to(R, (len(P), 3, 3)).copy()
    try:
        poses = Pose(P, Rs)
        inv = np.asarray(model.inverse_margins(poses), dtype=float).min(axis=-1)
        fwd = np.asarray(model.forward_margin(poses), dtype=float)
        return inv, fwd, np.ones(len(P), dtype=bool)
    except ScrewkinError:
        pass
    inv = np.zeros(len(P))
    fwd = np.zeros(len(P))
    ok = np.zeros(len(P), dtype=bool)
    for k, p in enumerate(P):
        try:
            rep = model.singularity(Pose(p, Rs[k]))
        except ScrewkinError:
            continue
        inv[k], fwd[k], ok[k] = rep.inverse_margin, rep.forward_margin, True
    return inv, fwd, ok


def _ik_on_grid(model: Any, P: np.ndarray, R: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """Motor coordinates of the reachable grid poses (0 elsewhere)."""
    from screwkin.errors import ScrewkinError

    batch = getattr(model, "evaluate_batch", None)
    if batch is not None:
        return np.asarray(batch(P, R).q, dtype=float)
    q = np.zeros((len(P), model.n_motors))
    idx = np.flatnonzero(ok)
    try:
        Rs = np.broadcast_to(R, (len(idx), 3, 3)).copy()
        q[idx] = np.asarray(model.inverse_kinematics(Pose(P[idx], Rs)), dtype=float)
        return q
    except ScrewkinError:
        pass
    Rs = np.broadcast_to(R, (len(P), 3, 3))
    for k in idx:
        try:
            q[k] = model.inverse_kinematics(Pose(P[k], Rs[k].copy()))
        except ScrewkinError:
            ok[k] = False
    return q


# --------------------------------------------------------------------------------------------


def result_of(
    scenario: Scenario,
    plan: PlanOutcome | None = None,
    track: TrackOutcome | None = None,
    error: BaseException | None = None,
) -> ScenarioResult:
    """Collect the figures of a run into a :class:`~planner.app.report.ScenarioResult`."""
    r = ScenarioResult(
        name=scenario.name,
        file=str(scenario.path),
        robot=scenario.robot.model,
        task=scenario.task.kind,
        inverse_margin_bound=scenario.margin.inverse,
        forward_margin_bound=scenario.margin.forward,
    )
    if error is not None:
        r.status = "failed"
        r.reason = f"{type(error).__name__}: {error}"
    if plan is not None:
        smp = plan.sample
        lim = scenario.limits
        r.duration_s = float(plan.trajectory.duration)
        r.solve_time_s = float(plan.solve_time)
        r.peak_speed_m_per_s, r.speed_limit_m_per_s, r.speed_ratio = _peak(smp.qdot, lim.velocity)
        r.peak_acceleration_m_per_s2, r.acceleration_limit_m_per_s2, r.acceleration_ratio = _peak(
            smp.qddot, lim.acceleration
        )
        if scenario.payload is not None:
            force = _force_peak(scenario, plan.trajectory.model, smp)
            r.peak_force_n, r.force_limit_n, r.force_ratio = force
        r.min_inverse_margin = float(np.min(smp.inverse_margins))
        r.min_forward_margin = float(np.min(smp.forward_margin))
        r.violations = list(plan.violations)
    if track is not None:
        e = track.position_error
        r.tracking_error_max_m = float(np.max(e)) if e.size else 0.0
        r.tracking_error_rms_m = float(np.sqrt(np.mean(e**2))) if e.size else 0.0
        o = track.orientation_error
        r.orientation_error_max_rad = float(np.max(o)) if o.size else 0.0
        r.violations += [f"tracking: {v}" for v in track.violations]
        if track.tick_times.size:
            r.tick_median_us = float(np.median(track.tick_times) * 1e6)
            r.tick_p99_us = float(np.percentile(track.tick_times, 99) * 1e6)
    return r


def _peak(values: np.ndarray, limit: np.ndarray) -> tuple[float, float, float]:
    peaks = np.max(np.abs(values), axis=0)
    ratios = peaks / limit
    j = int(np.argmax(ratios))
    return float(peaks[j]), float(limit[j]), float(ratios[j])


def _force_peak(
    scenario: Scenario, model: Any, smp: Any
) -> tuple[float, float | None, float | None]:
    """The peak motor force (N) on the check sample against its limit: per axis with
    ``force_n``, per foot (the planar motor's ``|(tau_x, tau_y)|``) with only ``foot_force_n``,
    and without a limit the largest ``|tau_j|`` (limit and ratio ``None``)."""
    tau = scenario.payload.on_sample(model, smp)
    lim = scenario.limits
    if lim.force is not None:
        return _peak(tau, lim.force)
    if lim.foot_force is not None:
        return _peak(np.linalg.norm(tau.reshape(len(tau), -1, 2), axis=-1), lim.foot_force)
    return float(np.max(np.abs(tau))), None, None


def is_failure(exc: BaseException) -> bool:
    """True for the errors that mean "planning or tracking failed" (exit code 1)."""
    from screwkin.errors import ScrewkinError

    return isinstance(exc, (PlannerError, ScrewkinError))
