"""A fixed geometric path of the platform and a timing along it.

The path is given as poses at uniform ``s in [0, 1]``. Its one representation, used by both the
time-optimal solver and the resulting trajectory, is

* motor coordinates ``q(s)``: a C2 cubic spline (scipy ``CubicSpline``, not-a-knot ends) through
  the inverse kinematics of the path poses (compiled where the model has a batch evaluation),
  so ``q'(s)`` and ``q''(s)`` are exact derivatives of the setpoints that are sent to the motors;
* the platform pose ``(p(s), R(s))``: a cubic spline of the position and, for the orientation,
  ``R(s) = exp([phi(s)]x) R_0`` with ``phi`` a cubic spline through the (continuously unwrapped)
  rotation vectors ``log(R_k R_0^T)``. This pose curve and ``q(s)`` interpolate the same data;
  between path points they differ by the interpolation error (fourth order in the spacing).

A :class:`PathTiming` ``s(t)`` has constant ``sddot`` between gridpoints, so ``sdot^2`` is
linear in ``s`` there: exactly the timing TOPP-RA computes.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.interpolate import CubicSpline

from screwkin.errors import InvalidInputError, ScrewkinError
from screwkin.manipulators.base import BatchEvaluation
from screwkin.pose import Pose, exp_so3, log_so3

from ..errors import LimitViolationError
from ._interp import left_jacobian, left_jacobian_derivative

__all__ = ["PathTiming", "PosePath", "SplinePath", "stack_poses"]


def stack_poses(poses: Pose | Sequence[Pose], name: str = "poses") -> Pose:
    """One batched :class:`Pose` ``(N,)`` from a batched Pose or a sequence of single poses."""
    if isinstance(poses, Pose):
        if poses.is_symbolic or poses.batch_shape == ():
            raise InvalidInputError(name, "expected a numeric batch of poses (N, 3), (N, 3, 3)")
        if len(poses.batch_shape) != 1:
            raise InvalidInputError(name, f"expected one batch axis, got {poses.batch_shape}")
        return poses
    items = list(poses)
    if not items or not all(isinstance(p, Pose) and p.batch_shape == () for p in items):
        raise InvalidInputError(name, "expected a batched Pose or a list of single numeric Poses")
    return Pose(np.stack([p.position for p in items]), np.stack([p.rotation for p in items]))


def _unwrap_rotvecs(w: np.ndarray) -> np.ndarray:
    """Rotation vectors made continuous: ``w + 2 pi n w/|w|`` nearest the previous one.

    ``|w_k + 2 pi n a_k - p|^2`` (``a_k`` the unit axis, ``p`` the previous unwrapped vector) is
    a quadratic in ``n`` with its minimum at ``a_k . (p - w_k) / (2 pi)``: the nearest integer,
    within ``-2 .. 2``, is the best ``n``.
    """
    out = np.array(w, dtype=float, copy=True)
    t = np.linalg.norm(out, axis=1)
    axes = np.divide(out, t[:, None], out=np.zeros_like(out), where=t[:, None] >= 1e-12)
    prev = out[0]
    for k in range(1, len(out)):
        if t[k] >= 1e-12:
            n = min(2.0, max(-2.0, float(np.rint(axes[k] @ (prev - out[k]) / (2 * np.pi)))))
            if n:
                out[k] += 2 * np.pi * n * axes[k]
        prev = out[k]
    return out


class PosePath:
    """The platform pose curve ``s in [0, 1] -> (p(s), R(s))`` through poses at uniform ``s``.

    It depends on the poses only, not on a robot: build it once for a path that many robots
    follow (a design sweep) and pass it to :class:`SplinePath` in place of the poses. The
    poses of the last ``s`` asked for are kept, so checking many robots at the same ``s``
    evaluates the curve once.

    Parameters
    ----------
    poses
        ``N >= 2`` poses at ``s_k = k / (N - 1)`` (a batched Pose or a list of Poses).

    Raises
    ------
    InvalidInputError
        Fewer than two poses, or poses that are not numeric.
    """

    def __init__(self, poses: Pose | Sequence[Pose]) -> None:
        poses = stack_poses(poses)
        n = len(poses)
        if n < 2:
            raise InvalidInputError(
                "poses", f"a path needs at least 2 poses at uniform s in [0, 1], got {n}"
            )
        self.poses = poses
        self.s = np.linspace(0.0, 1.0, n)
        self._R0 = poses.rotation[0]
        rel = poses.rotation @ np.swapaxes(self._R0, -1, -2)
        self._phi = CubicSpline(self.s, _unwrap_rotvecs(log_so3(rel)), bc_type="not-a-knot")
        self._dphi = self._phi.derivative(1)
        self._ddphi = self._phi.derivative(2)
        self._p = CubicSpline(self.s, poses.position, bc_type="not-a-knot")
        self._dp = self._p.derivative(1)
        self._ddp = self._p.derivative(2)
        self._last: tuple[np.ndarray, Pose] | None = None

    @property
    def position_spline(self) -> CubicSpline:
        """The platform position ``p(s)``, a cubic spline ``(3,)`` per ``s``, m."""
        return self._p

    def pose(self, s: np.ndarray) -> Pose:
        """Interpolated platform poses at ``s`` (batched)."""
        s = np.clip(np.asarray(s, dtype=float), 0.0, 1.0)
        last = self._last
        if last is not None and last[0].shape == s.shape and np.array_equal(last[0], s):
            return last[1]
        pose = Pose(self._p(s), exp_so3(self._phi(s)) @ self._R0)
        self._last = (s.copy(), pose)
        return pose

    def pose_derivatives(self, s: np.ndarray) -> tuple[Pose, np.ndarray, np.ndarray]:
        """Poses, path twists ``xi(s)`` and their ``s``-derivatives ``xi'(s)``, ``(N, 6)``.

        The path twist is the platform twist per unit ``ds``: ``[J_l(phi) phi'; p']``, so the
        platform twist is ``xi(s) sdot`` and its rate ``xi'(s) sdot^2 + xi(s) sddot``.
        """
        s = np.clip(np.asarray(s, dtype=float), 0.0, 1.0)
        phi, dphi, ddphi = self._phi(s), self._dphi(s), self._ddphi(s)
        J = left_jacobian(phi)
        omega = np.einsum("nij,nj->ni", J, dphi)
        domega = np.einsum("nij,nj->ni", J, ddphi) + np.einsum(
            "nij,nj->ni", left_jacobian_derivative(phi, dphi), dphi
        )
        pose = Pose(self._p(s), exp_so3(phi) @ self._R0)
        xi = np.concatenate([omega, self._dp(s)], axis=-1)
        dxi = np.concatenate([domega, self._ddp(s)], axis=-1)
        return pose, xi, dxi


class SplinePath:
    """The path ``s in [0, 1] -> (pose, q)`` through poses at uniform ``s``.

    Parameters
    ----------
    model
        A :class:`~screwkin.manipulators.base.ParallelManipulator`.
    poses
        ``N >= 2`` poses at ``s_k = k / (N - 1)`` (a batched Pose or a list of Poses), or their
        :class:`PosePath` (built once for many robots; its pose curve is shared).

    Raises
    ------
    InvalidInputError
        Fewer than two poses, or poses that are not numeric.
    LimitViolationError
        A path pose the model cannot reach; the message names its index and ``s``.
    """

    def __init__(self, model: Any, poses: Pose | Sequence[Pose] | PosePath) -> None:
        curve = poses if isinstance(poses, PosePath) else PosePath(poses)
        self.model = model
        self.curve = curve
        self.poses = curve.poses
        self.s = curve.s
        self.q_knots = _path_inverse_kinematics(model, curve.poses, self.s)
        self.q = CubicSpline(self.s, self.q_knots, bc_type="not-a-knot")
        self.dq = self.q.derivative(1)
        self.ddq = self.q.derivative(2)

    @property
    def n_motors(self) -> int:
        """Number of motor axes."""
        return self.q_knots.shape[1]

    @property
    def position_spline(self) -> CubicSpline:
        """The platform position ``p(s)``, a cubic spline ``(3,)`` per ``s``, m."""
        return self.curve.position_spline

    def motor_derivatives(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``q(s)``, ``q'(s)``, ``q''(s)``, each ``(len(s), n_motors)``."""
        s = np.clip(np.asarray(s, dtype=float), 0.0, 1.0)
        return self.q(s), self.dq(s), self.ddq(s)

    def pose(self, s: np.ndarray) -> Pose:
        """Interpolated platform poses at ``s`` (batched)."""
        return self.curve.pose(s)

    def pose_derivatives(self, s: np.ndarray) -> tuple[Pose, np.ndarray, np.ndarray]:
        """Poses, path twists and their ``s``-derivatives (:meth:`PosePath.pose_derivatives`)."""
        return self.curve.pose_derivatives(s)


def _path_inverse_kinematics(model: Any, poses: Pose, s: np.ndarray) -> np.ndarray:
    """Motor coordinates of the path poses ``(N, n_motors)``: by the model's compiled
    :class:`~screwkin.manipulators.base.BatchEvaluation` where it has one and every pose is
    reachable (the reference inverse kinematics to its parity tolerance), else by the
    reference, which names the first unreachable pose."""
    if isinstance(model, BatchEvaluation):
        batch = model.evaluate_batch(poses.position, poses.rotation)
        if bool(np.all(batch.reachable)):
            return np.array(batch.q, dtype=float)
    try:
        return np.asarray(model.inverse_kinematics(poses), dtype=float)
    except ScrewkinError:
        pass
    for k in range(len(poses)):
        try:
            model.inverse_kinematics(poses[k])
        except ScrewkinError as exc:
            raise LimitViolationError(
                f"path pose {k} of {len(poses)} (s = {s[k]:.4f})",
                [f"unreachable ({exc}); move or drop this pose, the timing cannot fix it"],
            ) from exc
    return np.asarray(model.inverse_kinematics(poses), dtype=float)


@dataclass(frozen=True)
class PathTiming:
    """A timing ``s(t)`` with constant ``sddot`` on each grid interval.

    Attributes
    ----------
    s
        Gridpoints ``(M,)``, increasing from 0 to 1.
    times
        Times at the gridpoints ``(M,)``, s, from 0.
    sdot
        Path speed at the gridpoints ``(M,)``, 1/s, non-negative.
    sddot
        Path acceleration on each interval ``(M - 1,)``, 1/s^2.
    """

    s: np.ndarray
    times: np.ndarray
    sdot: np.ndarray
    sddot: np.ndarray

    @classmethod
    def from_sdot_squared(cls, s: Any, b: Any) -> PathTiming:
        """Timing from gridpoints and ``b = sdot^2`` at them (``sdot^2`` linear in between).

        On interval ``i``: ``sddot_i = (b_{i+1} - b_i) / (2 ds_i)`` and
        ``dt_i = 2 ds_i / (sdot_i + sdot_{i+1})``.

        Raises
        ------
        InvalidInputError
            On non-increasing ``s``, negative ``b``, or two consecutive zero speeds (the path
            would never be traversed).
        """
        s = np.asarray(s, dtype=float)
        b = np.asarray(b, dtype=float)
        if s.ndim != 1 or s.shape != b.shape or len(s) < 2:
            raise InvalidInputError("s, b", "expected two 1-D arrays of equal length >= 2")
        if not (np.all(np.isfinite(s)) and np.all(np.isfinite(b))):
            raise InvalidInputError("s, b", "must be finite")
        ds = np.diff(s)
        if np.any(ds <= 0):
            raise InvalidInputError("s", "gridpoints must be strictly increasing")
        if np.any(b < -1e-12):
            raise InvalidInputError("b", f"sdot^2 must be non-negative, got min {b.min():.3g}")
        b = np.maximum(b, 0.0)
        sdot = np.sqrt(b)
        speed_sum = sdot[:-1] + sdot[1:]
        if np.any(speed_sum <= 0):
            i = int(np.flatnonzero(speed_sum <= 0)[0])
            raise InvalidInputError(
                "b", f"zero speed at both ends of interval {i} (s = {s[i]:.4g}): never traversed"
            )
        dt = 2 * ds / speed_sum
        times = np.concatenate([[0.0], np.cumsum(dt)])
        return cls(s, times, sdot, (b[1:] - b[:-1]) / (2 * ds))

    @property
    def duration(self) -> float:
        """Total time, s."""
        return float(self.times[-1])

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``s(t)``, ``sdot(t)``, ``sddot(t)`` at times in ``[0, duration]``."""
        t = np.asarray(t, dtype=float)
        i = np.clip(np.searchsorted(self.times, t, side="right") - 1, 0, len(self.sddot) - 1)
        tau = t - self.times[i]
        a = self.sddot[i]
        sdot = np.maximum(self.sdot[i] + a * tau, 0.0)
        s = np.clip(self.s[i] + self.sdot[i] * tau + 0.5 * a * tau**2, self.s[0], self.s[-1])
        return s, sdot, a
