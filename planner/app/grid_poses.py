"""Platform poses on grids of task coordinates (height and tilts), for the analysis maps.

A map of a robot's margins is drawn over coordinates along which they change. Here those are
the height ``z`` of the platform's reference point P and the tilts ``alpha`` (about x) and
``beta`` (about y) of ``R = R_z(gamma) R_y(beta) R_x(alpha)``:

* a six-dof robot keeps the ``(x, y)`` and the yaw ``gamma`` of a reference pose
  (:func:`six_dof_grid`);
* a 3-RPS robot has ``(z, alpha, beta)`` as its task coordinates; its parasitic
  ``(x, y, gamma)`` follow from the revolute constraints
  (:meth:`~screwkin.manipulators.ThreeRPS.complete_pose`, :func:`three_rps_grid`).

Both return the poses and a mask of the grid points where a pose exists.
"""

from __future__ import annotations

import numpy as np

from screwkin import Pose
from screwkin.errors import ScrewkinError
from screwkin.manipulators import ThreeRPS

__all__ = ["six_dof_grid", "three_rps_grid", "tilt_rotations", "tilts_of"]


def tilt_rotations(tilt_x: np.ndarray, tilt_y: np.ndarray, yaw: np.ndarray | float = 0.0):
    """``R_z(yaw) R_y(tilt_y) R_x(tilt_x)`` for arrays of angles (rad), ``(N, 3, 3)``."""
    a, b = np.atleast_1d(np.asarray(tilt_x, dtype=float)), np.asarray(tilt_y, dtype=float)
    g = np.broadcast_to(np.asarray(yaw, dtype=float), a.shape)
    ca, sa, cb, sb, cg, sg = np.cos(a), np.sin(a), np.cos(b), np.sin(b), np.cos(g), np.sin(g)
    R = np.empty((*a.shape, 3, 3))
    R[..., 0, 0], R[..., 0, 1], R[..., 0, 2] = (
        cg * cb,
        cg * sb * sa - sg * ca,
        cg * sb * ca + sg * sa,
    )
    R[..., 1, 0], R[..., 1, 1], R[..., 1, 2] = (
        sg * cb,
        sg * sb * sa + cg * ca,
        sg * sb * ca - cg * sa,
    )
    R[..., 2, 0], R[..., 2, 1], R[..., 2, 2] = -sb, cb * sa, cb * ca
    return R


def tilts_of(R: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(tilt_x, tilt_y, yaw)`` (rad) of rotations ``(..., 3, 3)``, the inverse of
    :func:`tilt_rotations` for ``|tilt_y| < 90 deg``."""
    R = np.asarray(R, dtype=float)
    tilt_y = -np.arcsin(np.clip(R[..., 2, 0], -1.0, 1.0))
    return np.arctan2(R[..., 2, 1], R[..., 2, 2]), tilt_y, np.arctan2(R[..., 1, 0], R[..., 0, 0])


def six_dof_grid(
    at: Pose, z: np.ndarray, tilt_x: np.ndarray, tilt_y: np.ndarray
) -> tuple[Pose, np.ndarray]:
    """Poses with P at ``(x, y)`` of ``at`` and height ``z`` (m), tilted by ``tilt_x``,
    ``tilt_y`` (rad) at the yaw of ``at``; all exist (the mask is all true)."""
    z = np.asarray(z, dtype=float).ravel()
    _, _, yaw = tilts_of(at.rotation)
    R = tilt_rotations(np.ravel(tilt_x), np.ravel(tilt_y), float(yaw))
    p = np.column_stack([np.full(z.size, at.position[0]), np.full(z.size, at.position[1]), z])
    return Pose(p, R), np.ones(z.size, dtype=bool)


def three_rps_grid(
    model: ThreeRPS, z: np.ndarray, tilt_x: np.ndarray, tilt_y: np.ndarray
) -> tuple[Pose, np.ndarray]:
    """Feasible 3-RPS poses with task coordinates ``(z, tilt_x, tilt_y)`` (m, rad).

    Each pose is completed by Newton (:meth:`~screwkin.manipulators.ThreeRPS.complete_pose`),
    warm-started from the previous grid point's parasitic ``(x, y, gamma)``; points where it
    fails are masked out (their pose is the level pose at that height, never used).
    """
    z, tx, ty = (np.asarray(v, dtype=float).ravel() for v in (z, tilt_x, tilt_y))
    p = np.zeros((z.size, 3))
    R = np.broadcast_to(np.eye(3), (z.size, 3, 3)).copy()
    ok = np.zeros(z.size, dtype=bool)
    p[:, 2] = z
    guess = (0.0, 0.0, 0.0)
    for k in range(z.size):
        try:
            pose = model.complete_pose(z[k], tx[k], ty[k], guess=guess)
        except ScrewkinError:
            guess = (0.0, 0.0, 0.0)
            continue
        p[k], R[k], ok[k] = pose.position, pose.rotation, True
        guess = (p[k, 0], p[k, 1], float(tilts_of(R[k])[2]))
    return Pose(p, R), ok
