"""The robot registry of scenario files: name -> spec -> model.

A scenario's ``[robot]`` table names a model (``model = "tsai_tahmasebi"``); the registry maps
the name to a :class:`RobotEntry`, which reads the rest of the table into a typed *spec* (a
frozen dataclass of SI values, read from unit-suffixed keys) and reads the task's poses in the
robot's pose format. The spec knows its number of motors (:attr:`RobotSpec.n_motors`), a length
scale (:attr:`RobotSpec.size`) and builds the model (:meth:`RobotSpec.build`).

==================  ===========================================================================
``model``           ``[robot]`` keys
==================  ===========================================================================
``tsai_tahmasebi``  symmetric: ``platform_radius_m``, ``limb_length_m``,
                    ``revolute_axis_angle_deg`` (default 0, tangential axes); general:
                    ``platform_points_m`` (3 x 3), ``revolute_axes`` (3 unit vectors),
                    ``limb_lengths_m`` (3), ``characteristic_length_m``; both: ``branches``
                    (three of +1/-1, default all +1)
``gough_stewart``   symmetric: ``base_radius_m``, ``platform_radius_m``,
                    ``base_half_angle_deg``, ``platform_half_angle_deg`` (default 10); general:
                    ``base_points_m``, ``platform_points_m`` (6 x 3 each)
``three_rps``       symmetric: ``base_radius_m``, ``platform_radius_m``; general:
                    ``base_points_m``, ``platform_points_m`` (3 x 3 each), ``base_axes`` (3 unit
                    revolute axes), ``characteristic_length_m``
(every model)       ``tool_offset_m`` (3, platform frame, default zero): the tool centre point T
==================  ===========================================================================

Tool centre point
-----------------
Task poses (start, goal, waypoints, fixed paths) are poses of the tool frame: the platform frame
moved to the tool centre point T, ``p_T = p_P + R o`` with ``o = tool_offset_m``, same
orientation. They are converted to platform poses at load, ``pose_P = pose_T (I, -o)``:
``p_P = p_T - R o`` (:func:`platform_pose`); everything after the loader (planner, controller,
exports, maps) works on platform poses of P.

Poses
-----
Six-dof robots take a full pose: ``{ position_m = [x, y, z], rotvec_deg = [rx, ry, rz] }``
(or ``rotvec_rad``). A 3-RPS robot has three dof, so a pose is given by its task coordinates,
``{ z_m = 0.25, tilt_deg = [alpha, beta] }`` (or ``tilt_rad``): the height of P and the tilts
about x and y in ``R = R_z(gamma) R_y(beta) R_x(alpha)``; the parasitic ``(x, y, gamma)`` follow
from the three revolute constraints (:meth:`~screwkin.manipulators.ThreeRPS.complete_pose`). A
full pose is also accepted for a 3-RPS robot when it lies on the motion manifold (constraint
residuals at most ``CONSTRAINT_TOL``, 1 nm, e.g. written out by a program); otherwise it is
refused with the miss. Fixed paths (``kind = "fixed_path"``) are poses interpolated in the
six-dimensional pose space, which leave a 3-RPS robot's motion manifold: they are refused for it.

Adding a robot: its model module in :mod:`screwkin.manipulators`, a module here with its spec
and its ``[robot]`` reader (as :mod:`planner.app.robots.gough_stewart`), one :func:`register`
call below, and its tests. The contract and the registry are in
:mod:`planner.app.robots.registry`, the pose readers in :mod:`planner.app.robots.poses`.
"""

from __future__ import annotations

from .gough_stewart import GoughStewartSpec, read_gough_stewart
from .poses import PoseSpec, platform_pose, read_full_pose, read_rotvec, read_tool_offset
from .registry import (
    MapExtent,
    PoseReader,
    RobotEntry,
    RobotSpec,
    read_robot,
    register,
    robot_entry,
    robot_names,
)
from .three_rps import ThreeRPSSpec, read_three_rps, read_three_rps_pose
from .tsai_tahmasebi import TsaiTahmasebiSpec, read_branches, read_tsai_tahmasebi

__all__ = [
    "GoughStewartSpec",
    "MapExtent",
    "PoseReader",
    "PoseSpec",
    "RobotEntry",
    "RobotSpec",
    "ThreeRPSSpec",
    "TsaiTahmasebiSpec",
    "platform_pose",
    "read_branches",
    "read_full_pose",
    "read_gough_stewart",
    "read_robot",
    "read_rotvec",
    "read_three_rps",
    "read_three_rps_pose",
    "read_tool_offset",
    "read_tsai_tahmasebi",
    "register",
    "robot_entry",
    "robot_names",
]

register(RobotEntry("tsai_tahmasebi", read_tsai_tahmasebi))
register(RobotEntry("gough_stewart", read_gough_stewart))
register(RobotEntry("three_rps", read_three_rps, read_three_rps_pose, fixed_paths=False))
