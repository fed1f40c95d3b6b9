"""Compiled argument checks: the single-pose check of :class:`screwkin.pose.Pose`, positive
finite entries."""

from __future__ import annotations

import math

from numba import njit

from .so3 import rotation_error

__all__ = ["pose_ok", "positive_finite"]


@njit(cache=True)
def pose_ok(p, R, tol):  # pragma: no cover - compiled
    """True when the position ``p`` (3,) is finite and ``rotation_error(R) <= tol``: the compiled
    single-pose check of :class:`screwkin.pose.Pose` (twin of
    ``screwkin.pose._python_rotation_ok``, which accepts exactly the same poses)."""
    for i in range(3):
        if not math.isfinite(p[i]):
            return False
    return rotation_error(R) <= tol


@njit(cache=True)
def positive_finite(x):  # pragma: no cover - compiled
    """True when every entry of the flat array ``x`` is finite and positive."""
    ok = True
    for v in x:
        ok = ok and 0.0 < v < math.inf
    return ok
