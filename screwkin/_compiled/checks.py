"""The compiled single-pose check of :class:`screwkin.pose.Pose`."""

from __future__ import annotations

import math

from numba import njit

from .so3 import rotation_error

__all__ = ["pose_ok"]


@njit(cache=True)
def pose_ok(p, R, tol):  # pragma: no cover - compiled
    """True when the position ``p`` (3,) is finite and ``rotation_error(R) <= tol``: the compiled
    single-pose check of :class:`screwkin.pose.Pose` (twin of
    ``screwkin.pose._python_rotation_ok``, which accepts exactly the same poses)."""
    for i in range(3):
        if not math.isfinite(p[i]):
            return False
    return rotation_error(R) <= tol
