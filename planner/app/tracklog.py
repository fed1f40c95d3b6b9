"""The per-tick log of a closed-loop run, and its NPZ file.

:class:`TickRecorder` wraps a controller for :func:`planner.control.simulate.simulate`: it
passes every call through and, after each tick (outside the timed ``step`` call), records the
measured pose and the target the controller was given, the command, the controller's status,
the backend's status, the number of active constraints and their labels (``velocity[j]``,
``inverse_margin[i]``, ... as :attr:`planner.control.rrc.StepReport.active_constraints` names
them). :func:`write_tracking_npz` writes that log with the simulator's true motion.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from screwkin import Pose

__all__ = ["TickLog", "TickRecorder", "write_tracking_npz"]


@dataclass
class TickLog:
    """Per tick ``k`` (``N`` ticks): ``measured`` and ``target`` poses (``(N, 3)`` m and
    ``(N, 3, 3)``), ``commands`` ``(N, n)`` (m/s), ``status`` and ``solver_status`` strings,
    ``n_active`` and the comma-joined ``active`` labels."""

    measured_position: list[np.ndarray] = field(default_factory=list)
    measured_rotation: list[np.ndarray] = field(default_factory=list)
    target_position: list[np.ndarray] = field(default_factory=list)
    target_rotation: list[np.ndarray] = field(default_factory=list)
    commands: list[np.ndarray] = field(default_factory=list)
    status: list[str] = field(default_factory=list)
    solver_status: list[str] = field(default_factory=list)
    n_active: list[int] = field(default_factory=list)
    active: list[str] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.status)


class TickRecorder:
    """A controller that records each tick into :attr:`log` (see the module docstring).

    Everything but ``step`` and the status accessors is the wrapped controller's. The
    simulator reads ``last_status`` and then ``last_n_active`` after each timed ``step``; the
    record is taken on the first of those reads, from the controller's ``last`` report.
    """

    def __init__(self, controller: Any) -> None:
        self._controller = controller
        self._pending: tuple[Pose, Pose] | None = None
        self.log = TickLog()

    def __getattr__(self, name: str) -> Any:
        return getattr(self._controller, name)

    def step(self, q: Any, pose: Pose, target: Pose, feedforward: Any = None) -> np.ndarray:
        """The wrapped controller's step; remembers the measured pose and the target."""
        self._pending = (pose, target)
        return self._controller.step(q, pose, target, feedforward)

    def _record(self) -> None:
        if self._pending is None:
            return
        pose, target = self._pending
        self._pending = None
        report = self._controller.last
        log = self.log
        log.measured_position.append(np.array(pose.position, dtype=float))
        log.measured_rotation.append(np.array(pose.rotation, dtype=float))
        log.target_position.append(np.array(target.position, dtype=float))
        log.target_rotation.append(np.array(target.rotation, dtype=float))
        log.commands.append(np.array(report.qdot, dtype=float))
        log.status.append(str(report.status))
        log.solver_status.append(str(report.solver_status))
        log.n_active.append(int(report.n_active))
        log.active.append(",".join(report.active_constraints))

    @property
    def last_status(self) -> str | None:
        """The status of the last tick (recorded on this read)."""
        self._record()
        return self._controller.last_status

    @property
    def last_n_active(self) -> int:
        """The number of active constraints of the last tick."""
        self._record()
        return self._controller.last_n_active


def write_tracking_npz(
    path: str | Path,
    result: Any,
    log: TickLog,
    joint_names: tuple[str, ...],
    *,
    robot: str | None = None,
    scenario: str | None = None,
) -> Path:
    """Write the closed-loop run to ``path``.

    Arrays over the ``N + 1`` simulated times: ``times`` (s), ``q`` (true motors, m),
    ``motor_velocity`` (m/s), ``position`` (m), ``rotation``, ``quaternion`` (x, y, z, w),
    ``position_error`` (m), ``orientation_error`` (rad), ``inverse_margins``,
    ``forward_margin``. Over the ``N`` ticks: ``tick_times`` (s), ``commands`` (m/s),
    ``measured_position``, ``measured_quaternion``, ``target_position``,
    ``target_quaternion``, ``status``, ``solver_status``, ``n_active``, ``active_rows``
    (comma-joined labels). Plus ``joint_names`` and a JSON ``metadata`` string (units, robot,
    scenario, the status counts).
    """
    n = len(log)

    def quat(positions: list[np.ndarray], rotations: list[np.ndarray]) -> np.ndarray:
        if not n:
            return np.zeros((0, 4))
        return Pose(np.array(positions), np.array(rotations)).as_quaternion()

    poses = Pose(np.asarray(result.positions), np.asarray(result.rotations))
    margins = np.asarray(result.margins, dtype=float)
    meta = {
        "joint_names": list(joint_names),
        "robot": robot,
        "scenario": scenario,
        "units": {
            "times": "s",
            "q": "m",
            "motor_velocity": "m/s",
            "commands": "m/s",
            "position": "m",
            "position_error": "m",
            "orientation_error": "rad",
            "tick_times": "s",
        },
        "statuses": dict(result.statuses),
    }
    np.savez(
        path,
        times=np.asarray(result.times),
        q=np.asarray(result.q),
        motor_velocity=np.asarray(result.motor_velocity),
        position=poses.position,
        rotation=poses.rotation,
        quaternion=poses.as_quaternion(),
        position_error=np.asarray(result.position_error),
        orientation_error=np.asarray(result.orientation_error),
        inverse_margins=margins[:, :-1],
        forward_margin=margins[:, -1],
        tick_times=np.asarray(result.tick_times),
        commands=np.array(log.commands).reshape(n, -1),
        measured_position=np.array(log.measured_position).reshape(n, 3),
        measured_quaternion=quat(log.measured_position, log.measured_rotation),
        target_position=np.array(log.target_position).reshape(n, 3),
        target_quaternion=quat(log.target_position, log.target_rotation),
        status=np.array(log.status, dtype=str),
        solver_status=np.array(log.solver_status, dtype=str),
        n_active=np.array(log.n_active, dtype=np.int64),
        active_rows=np.array(log.active, dtype=str),
        joint_names=np.array(list(joint_names), dtype=str),
        metadata=np.array(json.dumps(meta)),
    )
    return Path(path)
