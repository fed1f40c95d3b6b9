"""The trajectory result: sampling of poses, twists, motor setpoints and margins; export.

Two representations share one interface (:class:`Trajectory`):

* :class:`KnotTrajectory` (``Trajectory.from_knots``): knots of pose, twist and optionally twist
  rate, as the trajectory optimiser produces. Between knots ``k`` and ``k+1`` (duration ``h``)
  the position is a Hermite polynomial and the orientation is
  ``R(t) = exp([phi(t)]x) R_k``, ``phi`` a Hermite polynomial in the tangent space at knot
  ``k`` with ``phi(0) = 0``, ``phi(h) = log(R_{k+1} R_k^T)`` and derivatives that reproduce the
  knot twists through the left Jacobian (``omega = J_l(phi) phidot``). Without twist rates the
  segments are cubic (C1); with them they are quintic and match the rates too (C2).
  Motor coordinates come from the model's inverse kinematics of the interpolated pose, motor
  velocities from ``qdot = M xdot`` with ``M = Jq^-1 Jx``, and accelerations from
  ``qddot = M xddot + (DM[xdot]) xdot`` where the directional derivative of ``M`` along the
  twist is a central difference of ``M`` at the poses moved by ``+-eps`` along the twist
  (relative accuracy about 1e-9).
* :class:`PathTrajectory` (``Trajectory.from_path``): a
:class:`~planner.trajectory.path.SplinePath` and a
  :class:`~planner.trajectory.path.PathTiming` ``s(t)``, as the time-optimal solver produces. Motor
  values
  are exact derivatives of the path spline: ``qdot = q'(s) sdot``,
  ``qddot = q'(s) sddot + q''(s) sdot^2``.

Times are seconds from the start, in ``[0, duration]``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from screwkin.errors import InvalidInputError
from screwkin.pose import Pose, exp_so3, log_so3

from ._interp import (
    hermite_coefficients,
    left_jacobian,
    left_jacobian_derivative,
    polynomial_derivatives,
)
from .path import PathTiming, SplinePath, stack_poses

__all__ = [
    "KnotTrajectory",
    "PathTrajectory",
    "StateEvaluator",
    "Trajectory",
    "TrajectorySample",
]

#: ``evaluator(poses, twists, twist_rates) -> (q, qdot, qddot, inverse_margins, forward_margin)``
#: at ``N`` platform states (batched poses, ``(N, 6)`` twists and twist rates), shaped as in
#: :class:`TrajectorySample`, or ``None`` where it cannot evaluate them (e.g. a pose the robot
#: cannot take): :class:`KnotTrajectory` then uses the model's own methods.
StateEvaluator = Callable[[Pose, np.ndarray, np.ndarray], tuple[np.ndarray, ...] | None]


@dataclass(frozen=True)
class TrajectorySample:
    """A trajectory evaluated at ``N`` times.

    Attributes
    ----------
    times
        ``(N,)`` s.
    poses
        Batched :class:`~screwkin.pose.Pose` ``(N,)``.
    q, qdot, qddot
        Motor coordinates and their first two time derivatives, ``(N, n_motors)`` (m, m/s,
        m/s^2 for the shipped robots).
    twists
        Platform twists ``[omega; v_P]``, ``(N, 6)``, rad/s and m/s.
    inverse_margins
        ``(N, n_limbs)`` per-limb inverse margins (dimensionless).
    forward_margin
        ``(N,)`` forward margin (dimensionless).
    twist_rates
        ``(N, 6)`` twist time derivatives ``[alpha; a_P]`` (rad/s^2, m/s^2), or ``None`` when
        the trajectory does not provide them (a force limit then differentiates ``twists``).
    """

    times: np.ndarray
    poses: Pose
    q: np.ndarray
    qdot: np.ndarray
    qddot: np.ndarray
    twists: np.ndarray
    inverse_margins: np.ndarray
    forward_margin: np.ndarray
    twist_rates: np.ndarray | None = None

    def __post_init__(self) -> None:
        """Make every array read-only (a writeable one is copied first, as :class:`Pose` does),
        so a sample handed to several consumers (checker, exporters, caches) cannot be changed
        by one of them."""
        for name in _SAMPLE_ARRAYS:
            object.__setattr__(self, name, _read_only(getattr(self, name)))


#: The array fields of :class:`TrajectorySample` (``poses`` is a read-only :class:`Pose`).
_SAMPLE_ARRAYS = ("times", "q", "qdot", "qddot", "twists", "inverse_margins", "forward_margin")


def _read_only(a: Any) -> np.ndarray:
    """``a`` as a read-only float64 array: a writeable one is copied first, so neither the
    caller's array nor the stored one can change the other; a read-only one is kept."""
    arr = np.asarray(a, dtype=float)
    if arr.flags.writeable:
        arr = arr.copy()
    arr.setflags(write=False)
    return arr


class Trajectory(ABC):
    """A timed motion of the platform with its motor setpoints.

    Subclasses provide the pose/twist and motor evaluation; this class validates times,
    computes margins and exports. Build one with :meth:`from_knots` or :meth:`from_path`.
    """

    model: Any

    @property
    @abstractmethod
    def duration(self) -> float:
        """Total time, s."""

    @property
    @abstractmethod
    def knot_times(self) -> np.ndarray:
        """Times of the knots (or of the timing's gridpoints), s."""

    @abstractmethod
    def _pose_twist(self, t: np.ndarray) -> tuple[Pose, np.ndarray]:
        """Poses and twists at validated 1-D times."""

    @abstractmethod
    def _motors(self, t: np.ndarray) -> tuple[Pose, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Poses, twists, q, qdot, qddot at validated 1-D times."""

    def _twist_rates(self, t: np.ndarray) -> np.ndarray | None:
        """Twist rates at validated 1-D times, or ``None`` (the default) when not available."""
        return None

    @classmethod
    def from_knots(
        cls,
        model: Any,
        times: Any,
        poses: Pose | Sequence[Pose],
        twists: Any,
        twist_rates: Any = None,
    ) -> KnotTrajectory:
        """Hermite trajectory on SE(3) through knots (see :class:`KnotTrajectory`)."""
        return KnotTrajectory(model, times, poses, twists, twist_rates)

    @classmethod
    def from_path(cls, model: Any, path: SplinePath | Any, timing: PathTiming) -> PathTrajectory:
        """Trajectory along a fixed path with a timing ``s(t)`` (see :class:`PathTrajectory`).

        ``path`` is a :class:`~planner.trajectory.path.SplinePath` or the poses to build one from.
        """
        if not isinstance(path, SplinePath):
            path = SplinePath(model, path)
        return PathTrajectory(model, path, timing)

    def _times(self, times: Any) -> tuple[np.ndarray, bool]:
        t = np.asarray(times, dtype=float)
        scalar = t.ndim == 0
        t = np.atleast_1d(t)
        if t.ndim != 1 or not np.all(np.isfinite(t)):
            raise InvalidInputError("times", "expected finite times, a number or a 1-D array")
        T = self.duration
        tol = 1e-9 * max(T, 1.0)
        if np.any(t < -tol) or np.any(t > T + tol):
            raise InvalidInputError(
                "times",
                f"must lie in [0, duration = {T:.6g}] s, got [{t.min():.6g}, {t.max():.6g}]; "
                f"clip them to the trajectory's span",
            )
        return np.clip(t, 0.0, T), scalar

    def sample(self, times: Any) -> TrajectorySample:
        """Evaluate poses, motor setpoints, twists and margins at ``times`` (s)."""
        t, _ = self._times(times)
        poses, twists, q, qdot, qddot = self._motors(t)
        inv = np.asarray(self.model.inverse_margins(poses), dtype=float).reshape(len(t), -1)
        fwd = np.asarray(self.model.forward_margin(poses), dtype=float).reshape(len(t))
        rates = self._twist_rates(t)
        return TrajectorySample(t, poses, q, qdot, qddot, twists, inv, fwd, rates)

    def pose_at(self, t: Any) -> Pose:
        """Platform pose at time ``t`` (a single Pose for a scalar, batched for an array)."""
        tt, scalar = self._times(t)
        poses, _ = self._pose_twist(tt)
        return poses[0] if scalar else poses

    def twist_at(self, t: Any) -> np.ndarray:
        """Platform twist ``[omega; v_P]`` at ``t``: ``(6,)`` for a scalar, ``(N, 6)`` else."""
        tt, scalar = self._times(t)
        _, tw = self._pose_twist(tt)
        return tw[0] if scalar else tw

    def sample_at_rate(self, rate: float) -> TrajectorySample:
        """Samples at ``rate`` Hz from 0, plus the final time if it is not on the grid."""
        if not (np.isfinite(rate) and rate > 0):
            raise InvalidInputError("rate", f"must be a positive number of Hz, got {rate!r}")
        T = self.duration
        n = int(np.floor(T * rate + 1e-9))
        t = np.arange(n + 1) / rate
        if T - t[-1] > 1e-9:
            t = np.append(t, T)
        return self.sample(np.minimum(t, T))

    def _export_sample(self, rate: float, sample: TrajectorySample | None) -> TrajectorySample:
        """``sample`` when given (it must be ``sample_at_rate(rate)``), else that sampling."""
        if sample is None:
            return self.sample_at_rate(rate)
        if not isinstance(sample, TrajectorySample):
            raise InvalidInputError(
                "sample", f"expected a TrajectorySample, got {type(sample).__name__}"
            )
        return sample

    @property
    def joint_names(self) -> tuple[str, ...]:
        """The motor names of the model (``model.motor_names``; ``motor1 ..`` without them)."""
        from .export import joint_names

        return joint_names(self.model)

    def to_npz(
        self,
        path: str | Path,
        rate: float,
        *,
        sample: TrajectorySample | None = None,
        robot: str | None = None,
        scenario: str | None = None,
    ) -> None:
        """Write motor setpoints, poses, twists and margins sampled at ``rate`` Hz to ``.npz``.

        Arrays: ``times`` (s), ``q`` (m), ``qdot`` (m/s), ``qddot`` (m/s^2), ``position`` (m),
        ``rotation`` (N, 3, 3), ``quaternion`` (N, 4; x, y, z, w), ``rotvec`` (rad), ``twist``
        (rad/s, m/s), ``inverse_margins``, ``forward_margin``, ``rate`` (Hz), ``joint_names``
        and ``metadata`` (a JSON string: units, joint names, ``robot``, ``scenario``, rate);
        see :mod:`planner.trajectory.export`. :meth:`from_npz` reads it back.

        ``sample``: ``self.sample_at_rate(rate)`` when the caller already has it (written as
        given, not resampled).
        """
        from .export import write_npz

        smp = self._export_sample(rate, sample)
        write_npz(smp, path, self.joint_names, rate, robot=robot, scenario=scenario)

    def to_csv(
        self, path: str | Path, rate: float, *, sample: TrajectorySample | None = None
    ) -> None:
        """Write motor setpoints and poses sampled at ``rate`` Hz to a CSV file.

        One row per sample; the header names each column with its unit: ``t_s``, per motor
        ``{name}_m``, ``{name}_velocity_m_per_s``, ``{name}_acceleration_m_per_s2`` (names from
        the model, e.g. ``foot1_x``), ``px_m`` .. ``pz_m``, ``quat_x`` .. ``quat_w`` (unit
        quaternion, scalar last), ``rx_rad`` .. ``rz_rad`` (rotation vector), ``wx_rad_per_s``
        .. ``vz_m_per_s`` (twist), ``inverse_margin{i}``, ``forward_margin``. Numbers in their
        shortest round-trip form; :meth:`from_csv` reads the file back.

        ``sample``: ``self.sample_at_rate(rate)`` when the caller already has it (written as
        given, not resampled).
        """
        from .export import write_csv

        write_csv(self._export_sample(rate, sample), path, self.joint_names)

    def to_joint_trajectory(
        self, path: str | Path, rate: float, *, sample: TrajectorySample | None = None
    ) -> None:
        """Write a ``trajectory_msgs/JointTrajectory``-shaped YAML (``.yaml``) or JSON
        (``.json``) file of the motor setpoints at ``rate`` Hz
        (:func:`planner.trajectory.export.joint_trajectory`)."""
        from .export import write_joint_trajectory

        write_joint_trajectory(self._export_sample(rate, sample), path, self.joint_names)

    @staticmethod
    def from_csv(path: str | Path, model: Any = None) -> Trajectory:
        """Read a CSV written by :meth:`to_csv` back as a
        :class:`~planner.trajectory.export.SampledTrajectory`."""
        from .export import load_csv

        return load_csv(path, model)

    @staticmethod
    def from_npz(path: str | Path, model: Any = None) -> Trajectory:
        """Read an NPZ written by :meth:`to_npz` back as a
        :class:`~planner.trajectory.export.SampledTrajectory`."""
        from .export import load_npz

        return load_npz(path, model)


def _motor_map(model: Any, poses: Pose) -> np.ndarray:
    """``M = Jq^-1 Jx`` per pose, ``(N, n_motors, 6)``."""
    Jx, Jq = model.jacobians(poses)
    return np.linalg.solve(np.asarray(Jq, dtype=float), np.asarray(Jx, dtype=float))


def motor_rates(
    model: Any, poses: Pose, twists: np.ndarray, twist_rates: np.ndarray, eps: float = 1e-5
) -> tuple[np.ndarray, np.ndarray]:
    """Motor velocities and accelerations from platform twists and twist rates.

    .. math:: \\dot q = M \\dot x, \\qquad \\ddot q = M \\ddot x + DM[\\dot x]\\,\\dot x,
              \\qquad M = J_q^{-1} J_x,

    with ``DM[xdot] = |xdot| (M(g_+) - M(g_-)) / (2 eps)``, ``g_+-`` the poses moved by
    ``+-eps`` (rad or m) along the unit twist direction (left increments). The truncation error
    is ``O(eps^2)``.
    """
    M = _motor_map(model, poses)
    qdot = np.einsum("nij,nj->ni", M, twists)
    speed = np.linalg.norm(twists, axis=-1)
    moving = speed > 0
    direction = np.where(moving[:, None], twists / np.where(moving, speed, 1.0)[:, None], 0.0)
    plus = poses.integrate(direction, eps)
    minus = poses.integrate(direction, -eps)
    dM = (_motor_map(model, plus) - _motor_map(model, minus)) / (2 * eps)
    qddot = np.einsum("nij,nj->ni", M, twist_rates) + speed[:, None] * np.einsum(
        "nij,nj->ni", dM, twists
    )
    return qdot, qddot


class KnotTrajectory(Trajectory):
    """Hermite interpolation on SE(3) through knots of pose, twist (and twist rate).

    Parameters
    ----------
    model
        The robot model.
    times
        ``(K,)`` strictly increasing knot times, s, ``K >= 2``; the trajectory starts at
        ``times[0]`` which is taken as time 0 of :meth:`sample` (times are relative).
    poses
        ``K`` knot poses.
    twists
        ``(K, 6)`` platform twists ``[omega; v_P]`` at the knots.
    twist_rates
        ``(K, 6)`` twist time derivatives at the knots, or ``None`` for cubic segments.
    evaluator
        A faster evaluation of the motor values and margins at sampled states
        (:data:`StateEvaluator`; the planner passes its compiled knot kinematics, exact
        derivatives where :func:`motor_rates` differences ``M``). Default ``None``: the model's
        inverse kinematics, Jacobians and margins. It is not pickled (a copy samples with the
        model).

    Raises
    ------
    InvalidInputError
        On wrong shapes, non-finite values or non-increasing times.
    """

    def __init__(
        self,
        model: Any,
        times: Any,
        poses: Pose | Sequence[Pose],
        twists: Any,
        twist_rates: Any = None,
        *,
        evaluator: StateEvaluator | None = None,
    ) -> None:
        t = np.asarray(times, dtype=float)
        poses = stack_poses(poses)
        K = len(poses)
        if t.shape != (K,) or K < 2:
            raise InvalidInputError(
                "times", f"expected {K} knot times for {K} poses (at least 2), got {t.shape}"
            )
        if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
            raise InvalidInputError("times", "knot times must be finite and strictly increasing")
        tw = self._knot_array(twists, K, "twists")
        rates = None if twist_rates is None else self._knot_array(twist_rates, K, "twist_rates")
        self.model = model
        self._evaluator = evaluator
        self.knot_poses = poses
        self.knot_twists = _read_only(tw)
        self.knot_twist_rates = None if rates is None else _read_only(rates)
        self._t = _read_only(t - t[0])
        h = _read_only(np.diff(self._t))
        self._h = h
        R = poses.rotation
        Rk, Rn = R[:-1], R[1:]
        Phi = log_so3(Rn @ np.swapaxes(Rk, -1, -2))
        Jinv_end = np.linalg.inv(left_jacobian(Phi))
        d0 = tw[:-1, :3]
        d1 = np.einsum("kij,kj->ki", Jinv_end, tw[1:, :3])
        zeros = np.zeros_like(d0)
        p = poses.position
        if rates is None:
            rot_start, rot_end = [zeros, d0], [Phi, d1]
            pos_start, pos_end = [p[:-1], tw[:-1, 3:]], [p[1:], tw[1:, 3:]]
        else:
            dd0 = rates[:-1, :3]
            corr = np.einsum("kij,kj->ki", left_jacobian_derivative(Phi, d1), d1)
            dd1 = np.einsum("kij,kj->ki", Jinv_end, rates[1:, :3] - corr)
            rot_start, rot_end = [zeros, d0, dd0], [Phi, d1, dd1]
            pos_start = [p[:-1], tw[:-1, 3:], rates[:-1, 3:]]
            pos_end = [p[1:], tw[1:, 3:], rates[1:, 3:]]
        self._rot = _read_only(hermite_coefficients(rot_start, rot_end, h))
        self._pos = _read_only(hermite_coefficients(pos_start, pos_end, h))

    @property
    def evaluator(self) -> StateEvaluator | None:
        """The faster state evaluation given at construction (``None``: the model's own)."""
        return getattr(self, "_evaluator", None)

    def __getstate__(self) -> dict[str, Any]:
        """The state without the evaluator (it may hold compiled code)."""
        return {**self.__dict__, "_evaluator": None}

    def sample(self, times: Any) -> TrajectorySample:
        """Evaluate poses, motor setpoints, twists, twist rates and margins at ``times`` (s);
        the Hermite segments are evaluated once for all of them."""
        t, _ = self._times(times)
        poses, tw, rate = self._evaluate(t)
        evaluator = getattr(self, "_evaluator", None)
        out = None if evaluator is None else evaluator(poses, tw, rate)
        if out is None:
            model = self.model
            q = np.asarray(model.inverse_kinematics(poses), dtype=float).reshape(len(t), -1)
            qdot, qddot = motor_rates(model, poses, tw, rate)
            inv = np.asarray(model.inverse_margins(poses), dtype=float).reshape(len(t), -1)
            fwd = np.asarray(model.forward_margin(poses), dtype=float).reshape(len(t))
        else:
            q, qdot, qddot, inv, fwd = out
        return TrajectorySample(t, poses, q, qdot, qddot, tw, inv, fwd, rate)

    @staticmethod
    def _knot_array(x: Any, K: int, name: str) -> np.ndarray:
        arr = np.asarray(x, dtype=float)
        if arr.shape != (K, 6) or not np.all(np.isfinite(arr)):
            raise InvalidInputError(name, f"expected finite ({K}, 6) values, got {arr.shape}")
        return arr

    @property
    def duration(self) -> float:
        return float(self._t[-1])

    @property
    def knot_times(self) -> np.ndarray:
        return self._t.copy()

    @property
    def degree(self) -> int:
        """Polynomial degree of the segments: 3 (no twist rates) or 5."""
        return self._pos.shape[1] - 1

    def _evaluate(self, t: np.ndarray) -> tuple[Pose, np.ndarray, np.ndarray]:
        k = np.clip(np.searchsorted(self._t, t, side="right") - 1, 0, len(self._h) - 1)
        h = self._h[k]
        u = np.clip((t - self._t[k]) / h, 0.0, 1.0)
        phi, dphi, ddphi = polynomial_derivatives(self._rot[k], u, h)
        p, v, a = polynomial_derivatives(self._pos[k], u, h)
        J = left_jacobian(phi)
        omega = np.einsum("nij,nj->ni", J, dphi)
        domega = np.einsum("nij,nj->ni", J, ddphi) + np.einsum(
            "nij,nj->ni", left_jacobian_derivative(phi, dphi), dphi
        )
        poses = Pose(p, exp_so3(phi) @ self.knot_poses.rotation[k])
        return poses, np.concatenate([omega, v], -1), np.concatenate([domega, a], -1)

    def _pose_twist(self, t: np.ndarray) -> tuple[Pose, np.ndarray]:
        poses, tw, _ = self._evaluate(t)
        return poses, tw

    def twist_rate_at(self, t: Any) -> np.ndarray:
        """Time derivative of the platform twist at ``t``: ``(6,)`` or ``(N, 6)``."""
        tt, scalar = self._times(t)
        _, _, rate = self._evaluate(tt)
        return rate[0] if scalar else rate

    def state_at(self, t: Any) -> tuple[Pose, np.ndarray, np.ndarray]:
        """Pose, twist and twist rate at ``t`` from one evaluation of the Hermite segments
        (:meth:`pose_at`, :meth:`twist_at` and :meth:`twist_rate_at` at once)."""
        tt, scalar = self._times(t)
        poses, tw, rate = self._evaluate(tt)
        if scalar:
            return poses[0], tw[0], rate[0]
        return poses, tw, rate

    def _twist_rates(self, t: np.ndarray) -> np.ndarray:
        return self._evaluate(t)[2]

    def _motors(self, t: np.ndarray) -> tuple[Pose, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        poses, tw, rate = self._evaluate(t)
        q = np.asarray(self.model.inverse_kinematics(poses), dtype=float).reshape(len(t), -1)
        qdot, qddot = motor_rates(self.model, poses, tw, rate)
        return poses, tw, q, qdot, qddot


class PathTrajectory(Trajectory):
    """A fixed path traversed with a timing ``s(t)``.

    Parameters
    ----------
    model
        The robot model (the path's).
    path
        The :class:`~planner.trajectory.path.SplinePath`.
    timing
        The :class:`~planner.trajectory.path.PathTiming`; its gridpoints are the knots.
    """

    def __init__(self, model: Any, path: SplinePath, timing: PathTiming) -> None:
        if not isinstance(timing, PathTiming):
            raise InvalidInputError("timing", "expected a planner.trajectory.path.PathTiming")
        if abs(timing.s[0]) > 1e-12 or abs(timing.s[-1] - 1) > 1e-12:
            raise InvalidInputError("timing", "its gridpoints must run from s = 0 to s = 1")
        self.model = model
        self.path = path
        self.timing = timing

    @property
    def duration(self) -> float:
        return self.timing.duration

    @property
    def knot_times(self) -> np.ndarray:
        return self.timing.times.copy()

    def path_parameter(self, t: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``s(t)``, ``sdot(t)``, ``sddot(t)`` at times ``t`` (s)."""
        tt, _ = self._times(t)
        return self.timing.evaluate(tt)

    def _pose_twist(self, t: np.ndarray) -> tuple[Pose, np.ndarray]:
        s, sdot, _ = self.timing.evaluate(t)
        poses, xi, _ = self.path.pose_derivatives(s)
        return poses, xi * sdot[:, None]

    def _twist_rates(self, t: np.ndarray) -> np.ndarray:
        """``xi(s) sddot + xi'(s) sdot^2`` (the path twist and its ``s``-derivative)."""
        s, sdot, sddot = self.timing.evaluate(t)
        _, xi, dxi = self.path.pose_derivatives(s)
        return xi * sddot[:, None] + dxi * (sdot**2)[:, None]

    def _motors(self, t: np.ndarray) -> tuple[Pose, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        s, sdot, sddot = self.timing.evaluate(t)
        poses, xi, _ = self.path.pose_derivatives(s)
        q, dq, ddq = self.path.motor_derivatives(s)
        qdot = dq * sdot[:, None]
        qddot = dq * sddot[:, None] + ddq * (sdot**2)[:, None]
        return poses, xi * sdot[:, None], q, qdot, qddot
