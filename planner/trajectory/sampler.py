"""A per-tick reference sampler: pose and twist at one time in microseconds.

``Trajectory.pose_at`` / ``twist_at`` are vectorised: one call for one time pays numpy's
per-call overhead many times over (1.6-2.8 ms for one time, forty times a controller tick).
:class:`ReferenceSampler`
evaluates one time with no per-call allocation but its two outputs:

* for a :class:`~planner.trajectory.result.KnotTrajectory`, at any time, by one compiled call
  on the trajectory's own Hermite coefficients: with ``k`` the segment, ``h`` its length and
  ``u = (t - t_k) / h``,

  .. math::  \\phi = \\sum_j c^R_j u^j,\\quad p = \\sum_j c^p_j u^j,\\quad
             R = \\exp([\\phi]_\\times) R_k,\\quad
             \\omega = J_l(\\phi)\\, \\dot\\phi,\\quad v = \\dot p,

  ``dot`` the time derivative ``(1/h) d/du`` (the formulas of ``KnotTrajectory._evaluate``);
* for any other trajectory (anything with ``duration``, ``pose_at``, ``twist_at``), on the grid
  ``t_k = k dt`` of a control period ``dt``: every sample is computed once, batched, at
  construction, and a tick reads row ``round(t / dt)``.

Times are clipped to ``[0, duration]``, and past the end the twist is zero (the last pose is
held), as in :func:`planner.control.simulate.simulate`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

from screwkin._compiled.so3 import exp_left
from screwkin.pose import Pose

from ..errors import InvalidArgumentError
from .result import KnotTrajectory

__all__ = ["ReferenceSampler"]

#: Rotation angle below which the left Jacobian uses its series (as ``_interp._coefficients``).
_SERIES = 0.1


@njit(cache=True)
def _knot_sample(t, times, h, rot, pos, R_knots, R, p, tw):  # pragma: no cover - compiled
    """Pose ``(R, p)`` and twist ``tw`` of the Hermite segments at ``t`` (module docstring)."""
    K = h.shape[0]
    T = times[K]
    past = t > T
    t = min(max(t, 0.0), T)
    lo, hi = 0, K - 1
    while lo < hi:  # the last k with times[k] <= t
        mid = (lo + hi + 1) // 2
        if times[mid] <= t:
            lo = mid
        else:
            hi = mid - 1
    k = lo
    hk = h[k]
    u = min(max((t - times[k]) / hk, 0.0), 1.0)
    n = rot.shape[1]
    phi, dphi = np.zeros(3), np.zeros(3)
    for d in range(3):
        x, dx, up, dup = 0.0, 0.0, 1.0, 0.0
        y, dy = 0.0, 0.0
        for j in range(n):
            x += rot[k, j, d] * up
            y += pos[k, j, d] * up
            dx += rot[k, j, d] * dup
            dy += pos[k, j, d] * dup
            dup = (j + 1) * up
            up *= u
        phi[d], dphi[d] = x, dx / hk
        p[d] = y
        tw[3 + d] = dy / hk
    t2 = phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2]
    th = math.sqrt(t2)
    if th < _SERIES:
        a = 0.5 - t2 / 24 + t2 * t2 / 720 - t2 * t2 * t2 / 40320
        b = 1 / 6 - t2 / 120 + t2 * t2 / 5040 - t2 * t2 * t2 / 362880
    else:
        a = (1 - math.cos(th)) / (th * th)
        b = (th - math.sin(th)) / (th * th * th)
    # J_l(phi) dphi = dphi + a phi x dphi + b phi x (phi x dphi)
    c0 = phi[1] * dphi[2] - phi[2] * dphi[1]
    c1 = phi[2] * dphi[0] - phi[0] * dphi[2]
    c2 = phi[0] * dphi[1] - phi[1] * dphi[0]
    e0 = phi[1] * c2 - phi[2] * c1
    e1 = phi[2] * c0 - phi[0] * c2
    e2 = phi[0] * c1 - phi[1] * c0
    tw[0] = dphi[0] + a * c0 + b * e0
    tw[1] = dphi[1] + a * c1 + b * e1
    tw[2] = dphi[2] + a * c2 + b * e2
    exp_left(phi, R_knots[k], R)
    if past:
        for i in range(6):
            tw[i] = 0.0


class ReferenceSampler:
    """Pose and twist of a reference at one time per call (module docstring).

    Parameters
    ----------
    trajectory
        A :class:`~planner.trajectory.result.KnotTrajectory` (any time), or any trajectory with
        ``duration``, ``pose_at`` and ``twist_at`` (then ``dt`` is required).
    dt
        Control period (s) of the grid for a trajectory that is not a ``KnotTrajectory``.

    Raises
    ------
    InvalidArgumentError
        On a non-knot trajectory without a positive ``dt``.
    """

    def __init__(self, trajectory: Any, dt: float | None = None) -> None:
        self.duration = float(trajectory.duration)
        self._R, self._p, self._tw = np.zeros((3, 3)), np.zeros(3), np.zeros(6)
        self._knots = isinstance(trajectory, KnotTrajectory)
        if self._knots:
            tr = trajectory
            self._data = (
                np.ascontiguousarray(tr._t, dtype=float),
                np.ascontiguousarray(tr._h, dtype=float),
                np.ascontiguousarray(tr._rot, dtype=float),
                np.ascontiguousarray(tr._pos, dtype=float),
                np.ascontiguousarray(tr.knot_poses.rotation, dtype=float),
            )
            return
        if dt is None or not (math.isfinite(dt) and dt > 0):
            raise InvalidArgumentError(
                "dt", f"a {type(trajectory).__name__} is sampled on a grid: pass dt > 0 (s)"
            )
        self.dt = float(dt)
        n = math.floor(self.duration / self.dt + 1e-9)
        t = np.minimum(np.arange(n + 2) * self.dt, self.duration)
        poses = trajectory.pose_at(t)
        self._grid_R = np.ascontiguousarray(poses.rotation, dtype=float)
        self._grid_p = np.ascontiguousarray(poses.position, dtype=float)
        self._grid_tw = np.array(trajectory.twist_at(t), dtype=float)
        self._grid_tw[np.arange(n + 2) * self.dt > self.duration + 1e-12] = 0.0

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(R (3, 3), p (3,), twist (6,))`` at ``t`` (s); the arrays are reused by the next
        call (copy to keep them)."""
        if self._knots:
            _knot_sample(float(t), *self._data, self._R, self._p, self._tw)
            return self._R, self._p, self._tw
        k = round(float(t) / self.dt)
        k = min(max(k, 0), len(self._grid_p) - 1)
        if float(t) > self.duration and k < len(self._grid_p) - 1:
            k = len(self._grid_p) - 1
        return self._grid_R[k], self._grid_p[k], self._grid_tw[k]

    def pose_twist(self, t: float) -> tuple[Pose, np.ndarray]:
        """The pose (a fresh :class:`~screwkin.pose.Pose`) and a copy of the twist at ``t``."""
        R, p, tw = self.sample(t)
        return Pose(p.copy(), R.copy()), tw.copy()
