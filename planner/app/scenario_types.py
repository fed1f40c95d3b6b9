"""The typed form of a scenario file: the task, the fixed path and the planner, controller and
output settings, and the :class:`Scenario` that holds them (:mod:`planner.app.scenario` loads
and validates a file into these).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Literal

import numpy as np

from screwkin import Pose
from screwkin.manipulators.base import ParallelManipulator
from screwkin.pose import exp_so3, log_so3

from ..errors import InvalidArgumentError
from ..limits import (
    MotorLimits,
    PlatformBounds,
    SingularityMargin,
)
from ..limits.force import Dynamics
from .robots import (
    PoseSpec,
    RobotSpec,
)

__all__ = [
    "TRACKING_TOLERANCE_M",
    "ControllerSettings",
    "FixedPath",
    "OutputSettings",
    "PlannerSettings",
    "Scenario",
    "Task",
]

#: Default of ``[controller] tracking_tolerance_m``: the largest closed-loop position error
#: ``track`` accepts before it exits 1 (1 cm; the shipped scenarios track to about 1 mm).
TRACKING_TOLERANCE_M = 0.01


@dataclass(frozen=True)
class FixedPath:
    """A fixed platform path, timed by the time-optimal path parametrisation.

    ``shape = "circle"``: the platform centroid runs on a horizontal circle (``center``,
    ``radius``, from ``start_angle`` over ``sweep``, rad) at a constant orientation ``rotvec``.
    ``shape = "polyline"``: geodesic segments between ``vertices`` (positions linear,
    orientations along ``exp(s log(R_1 R_0^T)) R_0``), parametrised by the length
    ``|dp| + size * |dtheta|``.

    ``samples`` poses at uniform ``s`` in ``[0, 1]`` are handed to the planner. The path is
    that of the tool centre point, ``tool_offset`` (m, platform frame) from P; :meth:`poses`
    gives the platform's poses, ``p_P = p_T - R tool_offset``.
    """

    shape: Literal["circle", "polyline"]
    samples: int
    center: np.ndarray | None = None
    radius: float | None = None
    rotvec: np.ndarray | None = None
    start_angle: float = 0.0
    sweep: float = 2 * math.pi
    vertices: tuple[PoseSpec, ...] = ()
    tool_offset: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def poses(self, size: float = 0.1, samples: int | None = None) -> Pose:
        """``samples`` platform poses at uniform ``s`` in ``[0, 1]``, a batched :class:`Pose`.

        ``size`` (m) weighs rotation against translation in a polyline's length.
        """
        n = samples or self.samples
        s = np.linspace(0.0, 1.0, n)
        if self.shape == "circle":
            if self.center is None or self.radius is None or self.rotvec is None:
                raise InvalidArgumentError("path", "a circle needs its center, radius and rotvec")
            th = self.start_angle + s * self.sweep
            p = self.center + self.radius * np.stack([np.cos(th), np.sin(th), 0 * th], axis=1)
            R = np.broadcast_to(exp_so3(self.rotvec), (n, 3, 3)).copy()
            return Pose(p - R @ self.tool_offset, R)
        P = np.array([v.position for v in self.vertices])
        Rs = exp_so3(np.array([v.rotvec for v in self.vertices]))
        rel = log_so3(Rs[1:] @ np.swapaxes(Rs[:-1], -1, -2))
        seg = np.linalg.norm(np.diff(P, axis=0), axis=1) + size * np.linalg.norm(rel, axis=1)
        cum = np.concatenate([[0.0], np.cumsum(seg)]) / seg.sum()
        k = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
        u = (s - cum[k]) / (cum[k + 1] - cum[k])
        p = P[k] + u[:, None] * (P[k + 1] - P[k])
        R = exp_so3(u[:, None] * rel[k]) @ Rs[k]
        return Pose(p - R @ self.tool_offset, R)


@dataclass(frozen=True)
class Task:
    """What the platform has to do.

    Attributes
    ----------
    kind
        ``"point_to_point"``, ``"waypoints"`` (through ``waypoints`` in order, timing free) or
        ``"fixed_path"`` (along ``path``).
    start, goal
        End poses (for a fixed path: its first and last pose).
    waypoints
        Intermediate poses for ``"waypoints"``.
    path
        The fixed path, for ``"fixed_path"``.
    """

    kind: Literal["point_to_point", "waypoints", "fixed_path"]
    start: PoseSpec
    goal: PoseSpec
    waypoints: tuple[PoseSpec, ...] = ()
    path: FixedPath | None = None


@dataclass(frozen=True)
class PlannerSettings:
    """Settings of the free-path optimiser (:func:`planner.trajopt.plan.plan_trajectory`).

    ``knots``: knots of the first grid; ``objective``: the main term, ``"time"``, ``"effort"``
    or ``"margin"`` (weight 1); ``effort_weight`` and ``margin_weight``: extra weights of the
    effort and margin terms (dimensionless, >= 0); ``duration``: a fixed duration (s), required
    when the objective has no time term; ``smooth_ends``: zero platform twist rate at start and
    goal, so the motor accelerations ramp from and to zero instead of stepping there (TOML key
    ``smooth_ends``, a boolean).
    """

    knots: int = 30
    objective: str = "time"
    duration: float | None = None
    effort_weight: float = 0.0
    margin_weight: float = 0.0
    smooth_ends: bool = False

    def weights(self) -> dict[str, float]:
        """The objective as the planner's weight mapping."""
        w = {"time": 0.0, "effort": self.effort_weight, "margin": self.margin_weight}
        w[self.objective] = w[self.objective] + 1.0
        return {k: v for k, v in w.items() if v > 0}


@dataclass(frozen=True)
class ControllerSettings:
    """Settings of the resolved-rate controller and its closed-loop simulation.

    ``rate``: control rate (Hz, ``dt = 1 / rate``); ``solver``: ``"active-set"`` (the
    default: the controller's own compiled solver), ``"osqp"``, ``"daqp"`` or another
    qpsolvers backend name;
    ``position_gain`` and ``orientation_gain`` (1/s); ``barrier_gain`` (1/s): ``None`` (default)
    for the controller's adaptive barrier, or a fixed rate, ``dm/dt >= -barrier_gain (m - m_min)``;
    ``motor_lag`` (s, 0 for none);
    ``noise_position`` (m) and ``noise_orientation`` (rad): standard deviations of the measurement
    noise; ``settle``: extra time simulated after the trajectory ends (s); ``seed`` of the noise;
    ``tracking_tolerance`` (m): the largest position tracking error ``screwplan track`` accepts
    (exit code 1 above it).
    """

    rate: float = 500.0
    solver: str = "active-set"
    position_gain: float = 20.0
    orientation_gain: float = 20.0
    barrier_gain: float | None = None
    motor_lag: float = 0.0
    noise_position: float = 0.0
    noise_orientation: float = 0.0
    settle: float = 0.2
    seed: int = 0
    tracking_tolerance: float = TRACKING_TOLERANCE_M


@dataclass(frozen=True)
class OutputSettings:
    """``sample_rate``: rate of the exported motor setpoints (CSV, NPZ), Hz."""

    sample_rate: float = 200.0


@dataclass(frozen=True)
class Scenario:
    """A validated scenario.

    Attributes
    ----------
    path
        The file it was loaded from.
    name, description
        Short name (default: the file stem) and one-line description.
    robot
        The robot's spec from the registry (:mod:`planner.app.robots`): its geometry,
        ``n_motors`` and ``build()``.
    limits, margin, bounds
        Motor limits, singularity margin and optional platform bounds, as the planner takes them.
    task, planner, controller, output
        The task and the settings.
    payload
        The ``[payload]`` table as the planners' force-limit context
        (:class:`~planner.limits.force.Dynamics`: inertia, gravity, carriage masses), or
        ``None``.
    """

    path: Path
    name: str
    description: str
    robot: RobotSpec
    limits: MotorLimits
    margin: SingularityMargin
    bounds: PlatformBounds | None
    task: Task
    planner: PlannerSettings = field(default_factory=PlannerSettings)
    controller: ControllerSettings = field(default_factory=ControllerSettings)
    output: OutputSettings = field(default_factory=OutputSettings)
    payload: Dynamics | None = None

    def build_model(self) -> ParallelManipulator:
        """The robot model (built fresh on each call)."""
        return self.robot.build()

    def quick(self, knots: int = 12) -> Scenario:
        """A cheaper copy for smoke tests: fewer knots and at most 60 path samples.

        The planner gets ``knots`` knots, but at least 6 per phase of a waypoint tour (fewer
        cannot hold the limits between knots), and never more than the file asks for.
        """
        task = self.task
        if task.path is not None:
            task = replace(task, path=replace(task.path, samples=min(task.path.samples, 60)))
        wanted = max(knots, 6 * (len(task.waypoints) + 1) + 1)
        planner = replace(self.planner, knots=min(self.planner.knots, wanted))
        return replace(self, task=task, planner=planner)
