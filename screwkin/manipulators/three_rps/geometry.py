"""Geometry of the 3-RPS manipulator: tolerances, validated joint triangles, task rotations.

Shared by the reference model (:mod:`.model`) and its compiled twin (:mod:`._compiled`, which
reads the validated arrays through ``ThreeRPS.geometry_vector``); the coincidence and singularity
tolerances it shares with the Gough-Stewart model live in :mod:`screwkin.manipulators._checks`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ...errors import DegenerateGeometryError
from .._checks import COINCIDENCE_TOL, finite_array

__all__ = ["AXIS_FLOOR", "CONSTRAINT_TOL", "euler_zyx", "joint_triangle", "unit_axes"]

#: Largest ``|c_i|`` (metres) for which a numeric pose counts as feasible.
CONSTRAINT_TOL = 1e-9

#: A revolute axis shorter than this (before normalisation) is taken as zero.
AXIS_FLOOR = 1e-12


def joint_triangle(x: Any, name: str) -> np.ndarray:
    """Three joint centres ``x`` as a read-only ``(3, 3)`` array, metres.

    Raises
    ------
    InvalidInputError
        On a wrong shape or non-finite entries.
    DegenerateGeometryError
        When two points coincide or the three are collinear (relative to ``max(1, max |x|)``).
    """
    arr = finite_array(x, (3, 3), name)
    scale = max(1.0, float(np.abs(arr).max()))
    e1, e2 = arr[1] - arr[0], arr[2] - arr[0]
    for i, j in ((0, 1), (0, 2), (1, 2)):
        if np.linalg.norm(arr[i] - arr[j]) <= COINCIDENCE_TOL * scale:
            raise DegenerateGeometryError(f"{name}: points {i} and {j} coincide")
    if np.linalg.norm(np.cross(e1, e2)) <= COINCIDENCE_TOL * scale * scale:
        raise DegenerateGeometryError(f"{name}: the three points are collinear; spread them out")
    arr.setflags(write=False)
    return arr


def unit_axes(x: Any, name: str) -> np.ndarray:
    """Three revolute axis directions, normalised, as a read-only ``(3, 3)`` array.

    Raises
    ------
    DegenerateGeometryError
        When an axis is shorter than :data:`AXIS_FLOOR`.
    """
    axes = finite_array(x, (3, 3), name)
    n = np.linalg.norm(axes, axis=1)
    if np.any(n < AXIS_FLOOR):
        raise DegenerateGeometryError(
            f"{name}: axis {int(np.argmin(n))} is zero; give a direction for every revolute"
        )
    axes = axes / n[:, None]
    axes.setflags(write=False)
    return axes


def euler_zyx(gamma: float, beta: float, alpha: float) -> np.ndarray:
    """``R_z(gamma) R_y(beta) R_x(alpha)`` (radians)."""
    cg, sg, cb, sb, ca_, sa = (
        math.cos(gamma),
        math.sin(gamma),
        math.cos(beta),
        math.sin(beta),
        math.cos(alpha),
        math.sin(alpha),
    )
    Rz = np.array([[cg, -sg, 0.0], [sg, cg, 0.0], [0.0, 0.0, 1.0]])
    Ry = np.array([[cb, 0.0, sb], [0.0, 1.0, 0.0], [-sb, 0.0, cb]])
    Rx = np.array([[1.0, 0.0, 0.0], [0.0, ca_, -sa], [0.0, sa, ca_]])
    return Rz @ Ry @ Rx
