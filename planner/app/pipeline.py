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
* :func:`analyze_scenario`: margin maps of the robot through the start pose, over its tilts, its
  height and tilt, and an x-y slice where that varies (:class:`AnalysisOutcome`,
  :mod:`planner.app.maps`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from screwkin import Pose
from screwkin.manipulators.base import ParallelManipulator

from ..errors import PlannerError
from .maps import MAX_TILT, MarginMap, height_tilt_map, tilt_map, xy_map
from .report import ScenarioResult
from .scenario import Scenario

__all__ = [
    "CHECK_RATE",
    "AnalysisOutcome",
    "MarginMap",
    "PlanOutcome",
    "TrackOutcome",
    "TrackingError",
    "analyze_scenario",
    "controller_for",
    "plan_scenario",
    "result_of",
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
    """The analysis maps of a scenario (:class:`~planner.app.maps.MarginMap`): ``tilt`` (tilt
    about x by tilt about y), ``height_tilt`` (height by tilt about x) and ``xy`` (an x-y slice,
    ``None`` where nothing changes on it)."""

    tilt: MarginMap
    height_tilt: MarginMap
    xy: MarginMap | None = None

    @property
    def maps(self) -> tuple[MarginMap, ...]:
        """The maps present, in the order ``tilt``, ``height_tilt``, ``xy``."""
        return tuple(m for m in (self.tilt, self.height_tilt, self.xy) if m is not None)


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
    payload = scenario.payload
    if task.kind == "fixed_path":
        from ..topp.toppath import time_optimal_along_path

        assert task.path is not None  # the loader gives every fixed_path task its path
        poses = task.path.poses(scenario.robot.size)
        traj: Any = time_optimal_along_path(
            model,
            poses,
            scenario.limits,
            scenario.margin,
            bounds=scenario.bounds,
            **({} if payload is None else _dynamics_keywords(payload)),
        )
    else:
        from ..trajopt.plan import plan_trajectory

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
            **({} if payload is None else _dynamics_keywords(payload)),
            smooth_ends=p.smooth_ends,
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


def closed_loop_bounds(scenario: Scenario) -> Any:
    """The scenario's ``[bounds]`` for the controller, which holds all of them: the platform
    speed as twist rows, the height, tilt and spherical-joint cone as barrier rows checked at
    the pose each command reaches (:mod:`planner.control.bounds`), so the closed loop keeps
    them while it corrects a tracking error, not only the plan it follows."""
    return scenario.bounds


def controller_for(scenario: Scenario, model: Any, warmup: Pose | None = None) -> Any:
    """The :class:`~planner.control.rrc.ResolvedRateController` of the scenario's
    ``[controller]``, warmed up at ``warmup`` (its one-time compilation and first solver set-up
    done there, so no tick of the closed loop compiles or sets anything up) when given."""
    from ..control.rrc import ControllerGains, ResolvedRateController

    c = scenario.controller
    payload = scenario.payload
    return ResolvedRateController(
        model,
        scenario.limits,
        scenario.margin,
        bounds=closed_loop_bounds(scenario),
        dt=1.0 / c.rate,
        solver=c.solver,
        gains=ControllerGains(
            position=c.position_gain, orientation=c.orientation_gain, barrier=c.barrier_gain
        ),
        motor_lag=c.motor_lag,
        warmup=warmup,
        **({} if payload is None else _dynamics_keywords(payload)),
    )


def track_scenario(scenario: Scenario, plan: PlanOutcome, model: Any = None) -> TrackOutcome:
    """Track the planned trajectory with the QP resolved-rate controller in closed loop."""
    from ..control.simulate import simulate
    from .tracklog import TickRecorder

    model = scenario.build_model() if model is None else model
    c = scenario.controller
    warm = plan.trajectory.pose_at(0.0)
    controller = TickRecorder(controller_for(scenario, model, warmup=warm))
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
    scenario: Scenario,
    model: ParallelManipulator | None = None,
    resolution: int = 121,
    max_tilt: float = MAX_TILT,
) -> AnalysisOutcome:
    """The analysis maps of the scenario's robot through its start pose (:mod:`planner.app.maps`).

    ``resolution x resolution`` grids: margins over tilt about x by tilt about y (up to
    ``max_tilt`` rad) at the start's height, over height by tilt about x, and an x-y slice at
    the start's height and orientation where something changes on it (see
    :func:`~planner.app.maps.xy_map`).
    """
    model = scenario.build_model() if model is None else model
    return AnalysisOutcome(
        tilt=tilt_map(scenario, model, resolution, max_tilt),
        height_tilt=height_tilt_map(scenario, model, resolution, max_tilt),
        xy=xy_map(scenario, model, resolution),
    )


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
        if scenario.payload is not None and track.raw is not None:
            loop = _closed_loop_force(scenario, track.raw)
            r.closed_loop_peak_force_n, _, r.closed_loop_force_ratio = loop
        if track.tick_times.size:
            r.tick_median_us = float(np.median(track.tick_times) * 1e6)
            r.tick_p99_us = float(np.percentile(track.tick_times, 99) * 1e6)
            deadline = getattr(track.raw, "deadline", None) or {}
            if deadline:
                r.tick_p99_9_us = deadline["tick_p99_9"] * 1e6
                r.tick_max_us = deadline["tick_max"] * 1e6
                r.iterations_median = deadline["iterations_median"]
                r.iterations_max = deadline["iterations_max"]
                r.ticks_over_period = deadline["ticks_over_period"]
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
    payload = scenario.payload
    assert payload is not None  # called only for scenarios with a payload
    tau = payload.on_sample(model, smp)
    lim = scenario.limits
    if lim.force is not None:
        return _peak(tau, lim.force)
    if lim.foot_force is not None:
        return _peak(np.linalg.norm(tau.reshape(len(tau), -1, 2), axis=-1), lim.foot_force)
    return float(np.max(np.abs(tau))), None, None


def _closed_loop_force(scenario: Scenario, raw: Any) -> tuple[float, float | None, float | None]:
    """The peak motor force of the closed loop's commands (the inverse dynamics of the command
    twists and their rates at the true poses, :func:`planner.control.simulate.command_sample`)
    against the limit, as :func:`_force_peak`."""
    from ..control.simulate import command_sample

    model = scenario.build_model()
    smp = command_sample(
        model, raw.q, raw.qdot, raw.positions, raw.rotations, raw.margins, raw.period, True
    )
    return _force_peak(scenario, model, smp)


def is_failure(exc: BaseException) -> bool:
    """True for the errors that mean "planning or tracking failed" (exit code 1)."""
    from screwkin.errors import ScrewkinError

    return isinstance(exc, (PlannerError, ScrewkinError))
