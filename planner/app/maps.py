"""Analysis maps of a scenario's robot: margins on 2-D grids of poses where they change.

Three slices through the task's start pose (a platform pose of P):

* ``tilt``: tilt about x by tilt about y at the start's height (:func:`tilt_map`);
* ``height_tilt``: height by tilt about x at the start's tilt about y (:func:`height_tilt_map`);
* ``xy``: x by y at the start's height and orientation (:func:`xy_map`), only where something
  changes on it.

The tilts are ``alpha`` (about x) and ``beta`` (about y) of ``R = R_z(gamma) R_y(beta) R_x(alpha)``.
The robot spec builds the poses (:meth:`~planner.app.robots.RobotSpec.map_poses`: a six-dof
robot keeps the start's ``(x, y)`` and yaw, a 3-RPS robot completes its task coordinates
``(z, alpha, beta)`` through its constraints) and says what the maps span and which x-y slice
varies (:meth:`~planner.app.robots.RobotSpec.map_extent`): the Tsai-Tahmasebi robot's margins
do not change under an x-y translation (every foot moves alike), so its x-y slice shows only
the reachability within the travel limits, and only when those are finite; a 3-RPS robot has no
x-y slice (x and y are parasitic).

A grid point is *reachable* when its pose exists, every limb reaches it and the motors are within
their travel limits; *free* when it is reachable and both margins hold their bounds.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from screwkin import Pose
from screwkin.errors import ScrewkinError
from screwkin.manipulators.base import BatchEvaluation, ParallelManipulator
from screwkin.workspace import cell_widths

from .grid_poses import tilts_of

if TYPE_CHECKING:
    from .scenario import Scenario

__all__ = ["MAX_TILT", "MarginMap", "height_tilt_map", "margins_on_grid", "tilt_map", "xy_map"]

#: Default half-range of the tilt axes, rad (45 deg).
MAX_TILT = np.pi / 4


@dataclass
class MarginMap:
    """Margins on a grid of poses with two varying coordinates ``u`` and ``v``.

    Attributes
    ----------
    name
        ``"tilt"``, ``"height_tilt"`` or ``"xy"`` (file stems of the outputs).
    axes, units
        Names (``"tilt_x"``, ``"tilt_y"``, ``"z"``, ``"x"``, ``"y"``) and units (``"rad"``,
        ``"m"``) of ``u`` and ``v``.
    u, v
        Grid coordinates ``(nu,)``, ``(nv,)``.
    reachable, free
        ``(nv, nu)`` bool (see the module docstring).
    inverse_margin, forward_margin
        ``(nv, nu)``: smallest per-limb inverse margin and the forward margin, 0 where
        unreachable.
    fixed
        The coordinates held fixed, as text for titles.
    margins_vary
        ``False`` when the margins are the same at every grid point by construction (only the
        reachability is worth showing).
    task
        ``(k, 2)`` the task's platform poses projected on ``(u, v)`` (start, waypoints or path
        samples, goal; the fixed coordinates of a task pose may differ from the map's).
    """

    name: str
    axes: tuple[str, str]
    units: tuple[str, str]
    u: np.ndarray
    v: np.ndarray
    reachable: np.ndarray
    free: np.ndarray
    inverse_margin: np.ndarray
    forward_margin: np.ndarray
    fixed: str
    margins_vary: bool = True
    task: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))

    @property
    def reachable_fraction(self) -> float:
        """Fraction of the grid that is reachable."""
        return float(self.reachable.mean())

    @property
    def free_fraction(self) -> float:
        """Fraction of the grid that is reachable and singularity-free."""
        return float(self.free.mean())

    def measure(self, mask: np.ndarray) -> float:
        """Area of ``mask`` ``(nv, nu)`` in the grid's units (``units[0] * units[1]``), from
        the cells' Voronoi widths (:func:`screwkin.workspace.cell_widths`)."""
        return float(np.outer(cell_widths(self.v), cell_widths(self.u))[mask].sum())


def margins_on_grid(
    model: ParallelManipulator,
    poses: Pose,
    exists: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Smallest inverse margin, forward margin and reachability of ``N`` poses.

    Only the poses flagged in ``exists`` are evaluated; a pose is reachable when it exists,
    every limb reaches it and its motor coordinates lie in ``[lower, upper]`` (m). Margins are
    0 where unreachable. A model with :class:`~screwkin.manipulators.base.BatchEvaluation` is
    evaluated in one call; another model batched, and pose by pose if the batch raises.
    """
    n = len(exists)
    inv, fwd, q = np.zeros(n), np.zeros(n), np.zeros((n, model.n_motors))
    ok = np.asarray(exists, dtype=bool).copy()
    idx = np.flatnonzero(ok)
    P, R = poses.position[idx], poses.rotation[idx]
    if isinstance(model, BatchEvaluation):
        b = model.evaluate_batch(P, R)
        inv[idx], fwd[idx], q[idx] = b.inverse_margin, b.forward_margin, b.q
        ok[idx] = np.asarray(b.reachable, dtype=bool)
    else:
        try:
            batch = Pose(P, R)
            q[idx] = np.asarray(model.inverse_kinematics(batch), dtype=float)
            inv[idx] = np.asarray(model.inverse_margins(batch), dtype=float).min(axis=-1)
            fwd[idx] = np.asarray(model.forward_margin(batch), dtype=float)
        except ScrewkinError:
            for k in idx:
                try:
                    pose = Pose(poses.position[k], poses.rotation[k])
                    q[k] = model.inverse_kinematics(pose)
                    rep = model.singularity(pose)
                except ScrewkinError:
                    ok[k] = False
                    continue
                inv[k], fwd[k] = rep.inverse_margin, rep.forward_margin
    ok &= np.all((q >= lower) & (q <= upper), axis=1)
    return np.where(ok, inv, 0.0), np.where(ok, fwd, 0.0), ok


def _task_poses(scenario: Scenario) -> Pose:
    """The task's platform poses in order (the path's samples for a fixed path)."""
    task = scenario.task
    if task.path is not None:
        return task.path.poses(scenario.robot.size)
    specs = (task.start, *task.waypoints, task.goal)
    return Pose.from_rotvec(
        np.array([s.position for s in specs]), np.array([s.rotvec for s in specs])
    )


def _finish(
    scenario: Scenario,
    model: ParallelManipulator,
    grid: tuple[Pose, np.ndarray],
    meta: dict,
    task_uv: np.ndarray,
) -> MarginMap:
    u, v = meta["u"], meta["v"]
    inv, fwd, ok = margins_on_grid(model, *grid, scenario.limits.lower, scenario.limits.upper)
    m = scenario.margin
    shape = (len(v), len(u))
    free = ok & (inv >= m.inverse) & (fwd >= m.forward) & (inv > 0) & (fwd > 0)
    return MarginMap(
        reachable=ok.reshape(shape),
        free=free.reshape(shape),
        inverse_margin=inv.reshape(shape),
        forward_margin=fwd.reshape(shape),
        task=task_uv,
        **meta,
    )


def _start(scenario: Scenario) -> Pose:
    s = scenario.task.start
    return Pose.from_rotvec(s.position, s.rotvec)


def tilt_map(
    scenario: Scenario,
    model: ParallelManipulator | None = None,
    resolution: int = 121,
    max_tilt: float = MAX_TILT,
) -> MarginMap:
    """Margins over tilt about x (``u``) and tilt about y (``v``), both in ``+-max_tilt`` rad,
    at the start's height (and, for six-dof robots, its x-y and yaw)."""
    model = scenario.build_model() if model is None else model
    start = _start(scenario)
    tilts = np.linspace(-max_tilt, max_tilt, resolution)
    TX, TY = np.meshgrid(tilts, tilts)
    z = float(start.position[2])
    grid = scenario.robot.map_poses(model, start, np.full(TX.size, z), TX.ravel(), TY.ravel())
    alpha, beta, _ = tilts_of(_task_poses(scenario).rotation)
    meta = dict(name="tilt", axes=("tilt_x", "tilt_y"), units=("rad", "rad"), u=tilts, v=tilts)
    meta["fixed"] = f"z = {z:.3f} m"
    return _finish(scenario, model, grid, meta, np.column_stack([alpha, beta]))


def height_tilt_map(
    scenario: Scenario,
    model: ParallelManipulator | None = None,
    resolution: int = 121,
    max_tilt: float = MAX_TILT,
) -> MarginMap:
    """Margins over tilt about x (``u``, ``+-max_tilt`` rad) and height (``v``, m, the span of
    :meth:`~planner.app.robots.RobotSpec.map_extent`) at the start's tilt about y."""
    model = scenario.build_model() if model is None else model
    start = _start(scenario)
    lo, hi = scenario.robot.map_extent(float(start.position[2]), scenario.limits.upper).heights
    heights = np.linspace(lo, hi, resolution)
    tilts = np.linspace(-max_tilt, max_tilt, resolution)
    TX, Z = np.meshgrid(tilts, heights)
    beta = float(tilts_of(start.rotation)[1])
    grid = scenario.robot.map_poses(model, start, Z.ravel(), TX.ravel(), np.full(Z.size, beta))
    poses = _task_poses(scenario)
    task_uv = np.column_stack([tilts_of(poses.rotation)[0], poses.position[:, 2]])
    meta = dict(name="height_tilt", axes=("tilt_x", "z"), units=("rad", "m"), u=tilts, v=heights)
    meta["fixed"] = f"tilt about y = {np.degrees(beta) + 0.0:.1f} deg"
    return _finish(scenario, model, grid, meta, task_uv)


def xy_map(
    scenario: Scenario, model: ParallelManipulator | None = None, resolution: int = 121
) -> MarginMap | None:
    """Margins over x (``u``) and y (``v``), m, at the start's height and orientation.

    ``None`` when nothing changes on the slice or it does not exist: a robot whose x and y are
    not task coordinates, or whose margins are invariant under x-y translation while its travel
    limits are infinite (:class:`~planner.app.robots.MapExtent`). The slice spans
    ``+-xy_reach`` about the start.
    """
    model = scenario.build_model() if model is None else model
    start = _start(scenario)
    limits = scenario.limits
    extent = scenario.robot.map_extent(float(start.position[2]), limits.upper)
    bounded = bool(np.isfinite(limits.lower).any() or np.isfinite(limits.upper).any())
    if extent.xy_reach is None or not (extent.xy_margins_vary or bounded):
        return None
    span = np.linspace(-extent.xy_reach, extent.xy_reach, resolution)
    x, y = start.position[0] + span, start.position[1] + span
    X, Y = np.meshgrid(x, y)
    P = np.column_stack([X.ravel(), Y.ravel(), np.full(X.size, start.position[2])])
    R = np.broadcast_to(start.rotation, (X.size, 3, 3)).copy()
    grid = (Pose(P, R), np.ones(X.size, dtype=bool))
    rotvec = np.degrees(scenario.task.start.rotvec).round(1)
    meta = dict(name="xy", axes=("x", "y"), units=("m", "m"), u=x, v=y)
    meta["fixed"] = f"z = {start.position[2]:.3f} m, rotvec = {rotvec} deg"
    meta["margins_vary"] = extent.xy_margins_vary
    return _finish(scenario, model, grid, meta, _task_poses(scenario).position[:, :2])
