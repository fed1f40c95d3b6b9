"""The QP resolved-rate controller: one small QP per tick for the motor velocities.

Decision variable
-----------------
The motor velocities ``u = qdot`` (``n`` of them). With ``u`` as the variable every per-axis
limit (velocity, acceleration, travel damper) is a box, the cheapest constraint there is; the
platform twist follows from the velocity relation ``J_x xdot = J_q qdot`` as

.. math::  \\dot x = M u, \\qquad M = J_x^{-1} J_q ,

which is well defined wherever the forward margin is positive (the barrier keeps it so). The
alternative, ``xdot`` as the variable with ``qdot = J_q^{-1} J_x xdot``, would turn every box into
a dense row.

Cost (tracking task plus optional secondary tasks)
--------------------------------------------------

.. math::

    \\min_u\\ \\tfrac12 (M u - \\dot x_d)^T W (M u - \\dot x_d)
    + \\tfrac12 w_p |u - k_p (q_{ref} - q)|^2 + \\tfrac12 \\lambda |u|^2
    - w_m \\nabla\\Big(\\sum_i \\log(m_i - m_{i,min})\\Big) \\cdot M u ,

with the desired twist ``xdot_d = xdot_ff + K e``, ``e = [log(R_t R^T); p_t - p]`` the pose error on
SO(3) x R^3 (:meth:`screwkin.pose.Pose.error_to`) and ``K = diag(k_R I_3, k_p I_3)``. The task
is soft: its slack ``s = M u - xdot_d`` is eliminated analytically (the QP over ``(u, s)`` with
``s = M u - xdot_d`` and cost ``s^T W s / 2`` is the same problem with six more variables), so
the QP is always feasible whatever the target; :attr:`StepReport.task_residual` reports ``s``.

Hard constraints (never slack)
------------------------------
Tier 1, actuator limits (never relaxed; they always contain the previous command ``u_prev``):

* velocity ``|u_j| <= v_j`` and acceleration ``|u_j - u_prev,j| <= a_j dt`` (boxes);
* coupled foot limits ``|(u_{2i}, u_{2i+1})| <= V_i`` and ``|u_i - u_prev,i| <= A_i dt``, each
  disk replaced by the regular ``K``-gon inscribed in it (``K = foot_polygon_sides``, normals at
  odd multiples of ``pi/K``): ``n_k . u_i <= V_i cos(pi/K)``. The polygon lies inside the disk, so
  the approximation is conservative: it gives away at most a fraction ``1 - cos(pi/K)`` of the
  speed (1.9 % at ``K = 16``) in the directions between two vertices, and nothing at them.

Tier 2, state constraints (relaxed only when they cannot be met inside tier 1):

* travel limits as braking-consistent velocity dampers. With ``d = upper_j - X_j`` the distance
  left and ``a`` the deceleration the axis can always use,

  .. math::  u_j \\le \\beta(d) = \\mathrm{sign}(d)\\Big(\\sqrt{a^2 dt^2 + 2 a |d|} - a\\,dt\\Big),

  the largest ``u`` with ``u dt + u^2 / (2a) <= d``: this tick's step plus the continuous
  stopping distance stays inside the travel. It implies ``u <= sqrt(2 a d)`` and ``u dt <= d``,
  and it is recursively feasible: if ``u_k`` meets it, ``u_k - a dt`` (allowed by the
  acceleration box) meets it at the next tick. Outside the travel (``d < 0``) the same formula
  demands ``u <= -beta(|d|) < 0``: the axis heads back in (the gap shrinks quadratically once it
  is below ``a dt^2``). The lower limit is the mirror image. ``a`` is ``a_j``, reduced to
  ``A_i cos(pi/K) / sqrt(2)`` when the foot's acceleration is limited, so both axes of a foot can
  brake at once inside the acceleration polygon.
* foot travel regions: a polygon gives one damper per edge, ``n_e . u_i <= beta(b_e - n_e . X_i)``
  (braking along the edge normal); a disk of radius ``r`` gives the radial damper
  ``n . u_i <= beta(r' - |X_i - c|)``, ``n = (X_i - c) / |X_i - c|``, with
  ``r' = sqrt(r^2 - (dt V_t)^2)`` shrunk so that the tangential step (``V_t`` the largest foot
  speed) cannot carry the foot out within one tick. Braking consistency holds per edge (per
  direction); corners and the disk's curvature are not covered by that argument.
* the singularity margin as linearised barriers on every per-limb inverse margin and on the
  forward margin, ``G_i M u >= -gamma (m_i - m_min,i) / dt`` (``G`` from
  ``model.evaluate(..., gradients=True)``): a margin may close at most the fraction ``gamma`` of
  its excess per tick, and when below its bound it must grow by that fraction of the deficit.
  ``gamma = ControllerGains.barrier * dt``: the gain is a rate (1/s), so the barrier means the
  same at any control period. It must be small enough for the motors to follow the exponential
  approach ``m - m_min ~ exp(-gamma t / dt)`` within their acceleration limits (roughly
  ``barrier <~ a_max / v_max``); a barrier that is too stiff asks for braking the motors cannot
  do, and then it is relaxed (see below).

``X = q + tau v_est`` is where the motors come to rest if the command is held at zero: with
``motor_lag = tau > 0`` the controller runs the first-order lag model ``v' = (u - v) / tau`` on its
own commands (exact for a zero-order hold), and ``X`` obeys ``X_{k+1} = X_k + dt u_k`` exactly,
so the dampers hold for the lagged motors (whose position is a low-pass filter of ``X``).

Priority when hard constraints conflict (e.g. after a disturbance the motor is too fast to brake
before its limit): tier 1 always holds. Each tier-2 box bound that cannot be met is moved to
``u_prev -+ a dt`` (the axis brakes at the deceleration ``a`` above, which both axes of a foot can
use at once inside the acceleration polygon), within the tier-1 box, and each tier-2 row is
relaxed to the best value reachable inside the resulting box; the relaxed constraints are named
in :attr:`StepReport.relaxed`. If the rows still conflict jointly, or the solver fails, or the
kinematics cannot be evaluated (:class:`screwkin.errors.ScrewkinError`, singular ``J_x``), the
command is the braking fallback:
every axis slows toward zero at the damper's deceleration ``a``, clipped into the boxes where
that keeps tier 1 (``StepReport.status == "fallback"``). So :meth:`step` returns a
finite command and does not raise for any finite state.

Exactness
---------
OSQP runs at ``eps = 1e-7`` with polishing (see :class:`planner.control.qp.OsqpSettings`). The
general
rows are sent backed off by ``1e-6 (1 + |bound| + |row|_1)`` and the solution is clipped to the box
rows, so every hard limit holds to ``1e-9`` (checked each tick: a solution that breaks a true
bound by more than ``1e-9`` is replaced by the fallback).

Cost of a tick
--------------
:meth:`ResolvedRateController.step` allocates nothing but the command it returns: every
per-tick array is a segment of buffers preallocated at construction, the assembly before the
solve and the check after it are one compiled call each (:mod:`planner.control._kernel`), the
kinematics come packed from the model's ``state_vector`` when it has one (else ``evaluate`` is
packed), and :attr:`ResolvedRateController.last` builds its :class:`StepReport` from copies of
the buffers only when it is read. A loop that needs only the status and the number of active
constraints each tick reads :attr:`~ResolvedRateController.last_status` and
:attr:`~ResolvedRateController.last_n_active`, which count on the live buffers (one compiled
call, no report).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from screwkin.errors import ScrewkinError
from screwkin.pose import Pose

from ..errors import InvalidLimitsError, InvalidStateError
from ..limits import FootDisk, FootPolygon, MotorLimits, SingularityMargin
from . import _kernel as _k
from .qp import DenseQP, OsqpSettings, QPBackend, make_backend, to_problem

if TYPE_CHECKING:
    import qpsolvers

__all__ = [
    "ControllerGains",
    "ResolvedRateController",
    "StepReport",
    "TaskWeights",
    "braking_velocity",
]

#: Tolerance on true bounds below which a solution is accepted (units of each constraint).
LIMIT_TOLERANCE = 1e-9
#: Relative back-off of the general rows sent to the solver.
ROW_BACKOFF = 1e-6
#: Tolerance for reporting a constraint as active.
ACTIVE_TOLERANCE = 1e-7


def braking_velocity(d: Any, a: Any, dt: float) -> Any:
    """Largest velocity toward a limit ``d`` away that can still stop before it, m/s.

    .. math::  \\beta(d) = \\mathrm{sign}(d)\\big(\\sqrt{a^2 dt^2 + 2 a |d|} - a\\,dt\\big),

    the root of ``u dt + u^2 / (2 a) = d`` for ``d >= 0`` (one tick at ``u``, then braking at
    ``a``), mirrored for ``d < 0`` (beyond the limit: the result is negative, i.e. head back).
    ``d`` in m (``inf`` allowed), ``a`` in m/s^2, ``dt`` in s.
    """
    d = np.asarray(d, dtype=float)
    adt = a * dt
    return np.sign(d) * (np.sqrt(adt * adt + 2.0 * a * np.abs(d)) - adt)


@dataclass(frozen=True)
class ControllerGains:
    """Feedback gains.

    Parameters
    ----------
    position, orientation
        Pose-error gains ``k_p`` (1/s) and ``k_R`` (1/s): ``xdot_d = xdot_ff + K e``.
    posture
        Gain ``k_q`` (1/s) of the posture task ``u -> k_q (q_ref - q)``.
    barrier
        Barrier rate ``gamma / dt`` (1/s): a margin may close at most this fraction of its
        excess per second (``gamma = barrier * dt``, capped at 1).
    """

    position: float = 20.0
    orientation: float = 20.0
    posture: float = 1.0
    barrier: float = 5.0

    def __post_init__(self) -> None:
        for name in ("position", "orientation", "posture"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise InvalidLimitsError(f"gains.{name}", f"must be >= 0, got {v!r}")
        b = self.barrier
        if not (isinstance(b, (int, float)) and math.isfinite(b) and b > 0):
            raise InvalidLimitsError("gains.barrier", f"must be a positive rate (1/s), got {b!r}")


@dataclass(frozen=True)
class TaskWeights:
    """Cost weights.

    Parameters
    ----------
    position
        Weight on the linear-velocity residual, per (m/s)^2.
    orientation
        Weight on the angular-velocity residual, per (rad/s)^2 (default ``0.01``: a 0.1 m
        lever arm, so 1 rad/s counts like 0.1 m/s).
    posture
        ``w_p``, weight of the posture task, per (m/s)^2 of motor velocity (0 disables it).
    margin
        ``w_m``, reward on the rate of ``sum_i log(m_i - m_min,i)`` (0 disables it).
    damping
        ``lambda``, Tikhonov term on ``u`` that keeps the Hessian positive definite at an
        inverse singularity (where ``M`` loses rank).
    """

    position: float = 1.0
    orientation: float = 0.01
    posture: float = 0.0
    margin: float = 0.0
    damping: float = 1e-6

    def __post_init__(self) -> None:
        for name in ("position", "orientation", "posture", "margin", "damping"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise InvalidLimitsError(f"weights.{name}", f"must be >= 0, got {v!r}")
        if self.damping <= 0 and self.posture <= 0:
            raise InvalidLimitsError(
                "weights.damping", "must be positive unless the posture weight is (convexity)"
            )


@dataclass(slots=True)
class QPSnapshot:
    """A copy of one tick's QP, ``min x^T P x / 2 + q^T x`` s.t. ``lb <= x <= ub``,
    ``l <= A x <= u`` (the bounds as sent to the solver, i.e. with the row back-off)."""

    P: np.ndarray
    q: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    A: np.ndarray
    l: np.ndarray
    u: np.ndarray
    labels: tuple[str, ...]

    def to_problem(self) -> qpsolvers.Problem:
        """The QP as a :class:`qpsolvers.Problem`."""
        return to_problem(self.P, self.q, self.lb, self.ub, self.A, self.l, self.u)


@dataclass(slots=True)
class StepReport:
    """What one :meth:`ResolvedRateController.step` did.

    Attributes
    ----------
    qdot
        The command, ``(n,)`` m/s.
    status
        ``"solved"``, ``"relaxed"`` (solved after relaxing tier-2 constraints) or ``"fallback"``.
    solver_status
        The backend's status string (or why the fallback was taken).
    relaxed
        Names of the tier-2 constraints relaxed this tick.
    desired_twist
        ``xdot_d = xdot_ff + K e``, ``(6,)``.
    twist
        Platform twist of the command, ``M qdot`` (zeros if the kinematics failed).
    task_residual
        The task slack ``M qdot - xdot_d``, ``(6,)``.
    margins
        ``[inverse_margins; forward_margin]`` at the measured pose (empty if it failed).
    iterations
        Solver iterations (``-1`` if unknown).
    qp
        The QP of this tick (``None`` for a fallback taken before a QP was built).
    box_lower, box_upper
        The box on ``qdot`` after relaxation, ``(n,)``.
    box_sources
        ``(3, 2, n)`` candidate bounds ``[velocity, acceleration, travel] x [lower, upper]``.
    """

    qdot: np.ndarray
    status: str
    solver_status: str
    relaxed: tuple[str, ...]
    desired_twist: np.ndarray
    twist: np.ndarray
    task_residual: np.ndarray
    margins: np.ndarray
    iterations: int
    qp: QPSnapshot | None
    box_lower: np.ndarray
    box_upper: np.ndarray
    box_sources: np.ndarray = field(repr=False)

    @property
    def problem(self) -> qpsolvers.Problem | None:
        """This tick's QP as a :class:`qpsolvers.Problem` (``None`` if none was built)."""
        return None if self.qp is None else self.qp.to_problem()

    @property
    def slack(self) -> float:
        """Weighted-free size of the task slack, ``|M qdot - xdot_d|_2``."""
        return float(np.linalg.norm(self.task_residual))

    @property
    def n_active(self) -> int:
        """Number of binding box bounds and rows (cheap; see :attr:`active_constraints`)."""
        if self.qp is None:
            e = np.zeros((0, len(self.qdot)))
            return _k.count_active(
                self.qdot, self.box_lower, self.box_upper, e, e[:, 0], e[:, 0],
                ACTIVE_TOLERANCE, 1e-5,
            )  # fmt: skip
        return _k.count_active(
            self.qdot, self.box_lower, self.box_upper, self.qp.A, self.qp.l, self.qp.u,
            ACTIVE_TOLERANCE, 1e-5,
        )  # fmt: skip

    @property
    def active_constraints(self) -> tuple[str, ...]:
        """Names of the constraints that bind at ``qdot``.

        Box rows are named by the bound that defines them: ``"velocity[j]"``,
        ``"acceleration[j]"`` or ``"travel[j]"`` (ties name the first); general rows by their
        label (``"inverse_margin[i]"``, ``"forward_margin"``, ``"foot_polygon[i]"``,
        ``"foot_region[i]"``).
        """
        names: list[str] = []
        x = self.qdot
        kinds = ("velocity", "acceleration", "travel")
        for j in range(len(x)):
            for side, bound in ((0, self.box_lower[j]), (1, self.box_upper[j])):
                if abs(x[j] - bound) <= ACTIVE_TOLERANCE * (1 + abs(bound)):
                    cands = self.box_sources[:, side, j]
                    k = int(np.argmin(np.abs(cands - bound)))
                    name = f"{kinds[k]}[{j}]"
                    if name not in names:
                        names.append(name)
        if self.qp is not None and self.qp.A.shape[0]:
            r = self.qp.A @ x
            for i, label in enumerate(self.qp.labels):
                lo, hi = self.qp.l[i], self.qp.u[i]
                tol = 1e-5 * (1 + abs(r[i]))  # the rows were backed off by ~1e-6
                at_hi = np.isfinite(hi) and r[i] >= hi - tol
                at_lo = np.isfinite(lo) and r[i] <= lo + tol
                if (at_hi or at_lo) and label not in names:
                    names.append(label)
        return tuple(names)


def _regular_polygon_normals(sides: int) -> np.ndarray:
    """``(sides // 2, 2)`` unit normals at odd multiples of ``pi / sides`` (one per pair)."""
    k = np.arange(sides // 2)
    ang = (2 * k + 1) * np.pi / sides
    return np.stack([np.cos(ang), np.sin(ang)], axis=1)


class ResolvedRateController:
    """QP resolved-rate controller of a parallel manipulator (see the module docstring).

    Parameters
    ----------
    model
        A :class:`screwkin.manipulators.base.ParallelManipulator`; the controller calls
        ``model.state_vector(pose, True)`` once per tick if the model has it (the packed
        ``[q; J_x; J_q; inverse margins; forward margin; G]``, matrices row-major, as
        :meth:`screwkin.manipulators.TsaiTahmasebi.state_vector`), else
        ``model.evaluate(pose, gradients=True)``.
    limits
        Motor limits (``limits.n_axes == model.n_motors``).
    margin
        Lower bounds on the inverse and forward margins.
    dt
        Control period, s.
    solver
        ``"osqp"`` (persistent workspace, default), ``"daqp"`` (direct), or any installed
        ``qpsolvers`` backend name (also as ``"qpsolvers:<name>"``, which forces the generic
        path for OSQP/DAQP too).
    gains, weights
        :class:`ControllerGains` and :class:`TaskWeights`.
    q_ref
        Posture reference ``(n,)`` for the posture task (default: the first measured ``q``).
    motor_lag
        Time constant ``tau`` (s) of the motors' first-order response to the command, or 0.
    foot_polygon_sides
        Sides ``K`` (even, >= 4) of the polygons that replace the foot speed/acceleration disks.
    osqp_settings
        :class:`planner.control.qp.OsqpSettings` for the OSQP backend.

    Raises
    ------
    InvalidLimitsError
        On a bad ``dt``, gains, weights, solver name, or limits that do not fit the model.
    """

    def __init__(
        self,
        model: Any,
        limits: MotorLimits,
        margin: SingularityMargin,
        dt: float,
        solver: str = "osqp",
        gains: ControllerGains | None = None,
        weights: TaskWeights | None = None,
        *,
        q_ref: Any = None,
        motor_lag: float = 0.0,
        foot_polygon_sides: int = 16,
        osqp_settings: OsqpSettings | None = None,
    ) -> None:
        if not isinstance(limits, MotorLimits):
            raise InvalidLimitsError("limits", f"expected MotorLimits, got {type(limits).__name__}")
        if not isinstance(margin, SingularityMargin):
            raise InvalidLimitsError(
                "margin", f"expected SingularityMargin, got {type(margin).__name__}"
            )
        n = int(getattr(model, "n_motors", -1))
        n_limbs = int(getattr(model, "n_limbs", -1))
        if n <= 0 or n_limbs <= 0 or not hasattr(model, "evaluate"):
            raise InvalidLimitsError(
                "model", "expected a ParallelManipulator (n_motors, n_limbs, evaluate)"
            )
        limits = limits.bind(model)
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise InvalidLimitsError("dt", f"must be a positive number of seconds, got {dt!r}")
        lag_ok = isinstance(motor_lag, (int, float)) and math.isfinite(motor_lag)
        if not (lag_ok and motor_lag >= 0):
            raise InvalidLimitsError("motor_lag", f"must be >= 0 s, got {motor_lag!r}")
        if not (isinstance(foot_polygon_sides, int) and foot_polygon_sides >= 4):
            raise InvalidLimitsError("foot_polygon_sides", "must be an even integer >= 4")
        if foot_polygon_sides % 2:
            raise InvalidLimitsError("foot_polygon_sides", "must be even (symmetric polygon)")
        if limits.has_feet and n % 2:
            raise InvalidLimitsError("limits", "foot limits need an even number of motor axes")
        self.model = model
        self.limits = limits
        self.margin = margin
        self.dt = float(dt)
        self.gains = gains or ControllerGains()
        self.weights = weights or TaskWeights()
        self.motor_lag = float(motor_lag)
        self.n = n
        self.n_limbs = n_limbs
        self._q_ref = None if q_ref is None else self._vector(q_ref, n, "q_ref")
        self._lag_alpha = math.exp(-self.dt / self.motor_lag) if self.motor_lag > 0 else 0.0
        self._m_min = np.concatenate([np.full(n_limbs, margin.inverse), [margin.forward]]).astype(
            float
        )
        self._cos = math.cos(math.pi / foot_polygon_sides)
        self._gamma = min(1.0, self.gains.barrier * self.dt)
        self.foot_polygon_sides = foot_polygon_sides

        # --- per-axis braking deceleration and tier-1 boxes ---
        acc = limits.acceleration.copy()
        if limits.foot_acceleration is not None:
            foot_a = np.repeat(limits.foot_acceleration, 2) * self._cos / math.sqrt(2)
            acc = np.minimum(acc, foot_a)
        self._brake_acc = acc
        self._adt = limits.acceleration * self.dt

        # --- general rows: barriers, foot polygons, foot regions ---
        labels: list[str] = [f"inverse_margin[{i}]" for i in range(n_limbs)] + ["forward_margin"]
        pattern = [np.ones((n_limbs + 1, n), dtype=bool)]
        rows_const: list[np.ndarray] = []
        n_feet = n // 2
        self._poly_rows = slice(0, 0)
        self._region_rows = slice(0, 0)
        start = n_limbs + 1
        if limits.foot_speed is not None or limits.foot_acceleration is not None:
            normals = _regular_polygon_normals(foot_polygon_sides)
            Apoly = np.zeros((n_feet * len(normals), n))
            for i in range(n_feet):
                Apoly[i * len(normals) : (i + 1) * len(normals), 2 * i : 2 * i + 2] = normals
                labels += [f"foot_polygon[{i}]"] * len(normals)
            pattern.append(Apoly != 0)
            rows_const.append(Apoly)
            self._poly_rows = slice(start, start + len(Apoly))
            start += len(Apoly)
            k = len(normals)
            self._poly_speed = (
                None if limits.foot_speed is None else np.repeat(limits.foot_speed, k) * self._cos
            )
            self._poly_acc = (
                None
                if limits.foot_acceleration is None
                else np.repeat(limits.foot_acceleration, k) * self._cos * self.dt
            )
        # Foot regions: polygon edges (constant rows) and disks (one row, recomputed).
        self._edge_rows: list[tuple[int, int, np.ndarray, float, float]] = []
        self._disk_rows: list[tuple[int, int, np.ndarray, float, float]] = []
        if limits.foot_regions is not None:
            foot_v = np.hypot(limits.velocity[0::2], limits.velocity[1::2])
            if limits.foot_speed is not None:
                foot_v = np.minimum(foot_v, limits.foot_speed)
            region_rows = []
            for i, region in enumerate(limits.foot_regions):
                if isinstance(region, FootPolygon):
                    for e in range(len(region.b)):
                        nrm = region.A[e]
                        a_n = self._axis_brake(i, nrm)
                        self._edge_rows.append((start + len(region_rows), i, nrm, region.b[e], a_n))
                        row = np.zeros(n)
                        row[2 * i : 2 * i + 2] = nrm
                        region_rows.append(row)
                        labels.append(f"foot_region[{i}]")
                elif isinstance(region, FootDisk):
                    r = region.radius
                    r_eff = math.sqrt(max(r * r - (self.dt * foot_v[i]) ** 2, 0.25 * r * r))
                    # any radial direction: the smallest of the two axes' and the foot's
                    a_n = float(np.min(limits.acceleration[2 * i : 2 * i + 2]))
                    if limits.foot_acceleration is not None:
                        a_n = min(a_n, float(limits.foot_acceleration[i]) * self._cos)
                    self._disk_rows.append(
                        (start + len(region_rows), i, np.asarray(region.center), r_eff, a_n)
                    )
                    row = np.zeros(n)
                    row[2 * i : 2 * i + 2] = 1.0
                    region_rows.append(row)
                    labels.append(f"foot_region[{i}]")
            Areg = np.array(region_rows).reshape(-1, n)
            pattern.append(Areg != 0)
            rows_const.append(Areg)
            self._region_rows = slice(start, start + len(Areg))
            start += len(Areg)
        self._qp = DenseQP(n, np.vstack(pattern), labels)
        self._A_const = np.zeros((self._qp.m_rows, n))
        if rows_const:
            self._A_const[n_limbs + 1 :] = np.vstack(rows_const)
        self._qp.A[:] = self._A_const
        n_poly = self._poly_rows.stop - self._poly_rows.start
        if n_poly == 0:
            self._poly_speed = self._poly_acc = None
        self._k_poly_speed = (
            np.full(n_poly, np.inf) if self._poly_speed is None else self._poly_speed
        )
        self._k_poly_acc = np.full(n_poly, np.inf) if self._poly_acc is None else self._poly_acc
        er = self._edge_rows
        self._k_edges = (
            np.array([e[0] for e in er], dtype=np.int64),
            np.array([e[1] for e in er], dtype=np.int64),
            np.array([e[2] for e in er], dtype=float).reshape(-1, 2),
            np.array([e[3] for e in er], dtype=float),
            np.array([e[4] for e in er], dtype=float),
        )
        dr = self._disk_rows
        self._k_disks = (
            np.array([e[0] for e in dr], dtype=np.int64),
            np.array([e[1] for e in dr], dtype=np.int64),
            np.array([e[2] for e in dr], dtype=float).reshape(-1, 2),
            np.array([e[3] for e in dr], dtype=float),
            np.array([e[4] for e in dr], dtype=float),
        )
        self.solver_name = solver
        self._backend: QPBackend = make_backend(solver, self._qp, osqp_settings)
        self._init_buffers(n_poly)
        self._zero6 = np.zeros(6)
        # The report of the last tick is built when ``last`` is read (see ``last``).
        self._last: StepReport | None = None
        self._pending: tuple[str, str, int, bool, bool] | None = None
        # What the cheap accessors ``last_status`` / ``last_n_active`` need of the last tick.
        self._status: str | None = None
        self._rows = False
        self._no_rows = np.zeros((0, n))
        self._no_bounds = np.zeros(0)

    def _init_buffers(self, n_poly: int) -> None:
        """Preallocate everything a tick touches: one flat float buffer ``_fb`` (constants,
        state and work segments, :data:`planner.control._kernel.F_SEGMENTS`), the integer layout
        ``_ci`` the kernels read it with, the relaxed flags, and the packed kinematic state."""
        n, nb, m = self.n, self.n_limbs + 1, self._qp.m_rows
        ne, nd = len(self._edge_rows), len(self._disk_rows)
        sizes = {
            "velocity": n, "adt": n, "brake_acc": n, "lower": n, "upper": n, "K": 6, "W": 6,
            "m_min": nb, "A_const": m * n, "poly_speed": n_poly, "poly_acc": n_poly,
            "edge_nrm": 2 * ne, "edge_b": ne, "edge_a": ne, "disk_c": 2 * nd, "disk_r": nd,
            "disk_a": nd, "scalars": len(_k.F_SCALARS), "u_prev": n, "v_est": n, "q_ref": n,
            "X": n, "src": 6 * n, "err": 6, "xd": 6, "margins": nb, "M": 6 * n, "true_l": m,
            "true_u": m, "x": n, "twist": 6, "residual": 6,
        }  # fmt: skip
        starts = np.concatenate([[0], np.cumsum([sizes[k] for k in _k.F_SEGMENTS])])
        self._fb = np.zeros(int(starts[-1]))
        f = {name: self._fb[starts[i] : starts[i + 1]] for i, name in enumerate(_k.F_SEGMENTS)}
        lim, w, g = self.limits, self.weights, self.gains
        f["velocity"][:] = lim.velocity
        f["adt"][:] = self._adt
        f["brake_acc"][:] = self._brake_acc
        f["lower"][:] = lim.lower
        f["upper"][:] = lim.upper
        f["K"][:] = [g.orientation] * 3 + [g.position] * 3
        f["W"][:] = [w.orientation] * 3 + [w.position] * 3
        f["m_min"][:] = self._m_min
        f["A_const"][:] = self._A_const.reshape(-1)
        f["poly_speed"][:] = self._k_poly_speed
        f["poly_acc"][:] = self._k_poly_acc
        edges, disks = self._k_edges, self._k_disks
        f["edge_nrm"][:] = edges[2].reshape(-1)
        f["edge_b"][:] = edges[3]
        f["edge_a"][:] = edges[4]
        f["disk_c"][:] = disks[2].reshape(-1)
        f["disk_r"][:] = disks[3]
        f["disk_a"][:] = disks[4]
        scalars = {
            "gamma": self._gamma, "dt": self.dt, "w_post": w.posture, "k_post": g.posture,
            "w_damp": w.damping, "w_margin": w.margin, "backoff": ROW_BACKOFF,
            "lag": self.motor_lag, "lag_alpha": self._lag_alpha, "tolerance": LIMIT_TOLERANCE,
        }  # fmt: skip
        f["scalars"][:] = [scalars[k] for k in _k.F_SCALARS]
        header = [n, nb, m, self._poly_rows.start, self._poly_rows.stop, ne, nd]
        self._ci = np.concatenate(
            [header, starts, self._qp.offsets, edges[0], edges[1], disks[0], disks[1]]
        ).astype(np.int64)
        self._flags = np.zeros(n + m, dtype=np.bool_)
        self._u_prev = f["u_prev"]
        self._v_est = f["v_est"]
        self._q_ref_buf = f["q_ref"]
        if self._q_ref is not None:
            self._q_ref_buf[:] = self._q_ref
        # Work segments (everything after the state): copied once when a report is built.
        self._work_start = int(starts[_k.F_SEGMENTS.index("X")])
        self._work = {
            name: (int(starts[i]) - self._work_start, int(starts[i + 1]) - self._work_start)
            for i, name in enumerate(_k.F_SEGMENTS)
            if starts[i] >= self._work_start
        }
        self._f = f
        # Packed kinematic state [q; J_x; J_q; inverse margins; forward margin; G] (row-major).
        self._kin_size = n + 36 + 6 * n + nb + 6 * nb
        self._kin = np.zeros(self._kin_size)
        sv = getattr(self.model, "state_vector", None)
        self._state_vector = sv if callable(sv) else None

    # ------------------------------------------------------------------ helpers

    def _axis_brake(self, foot: int, direction: np.ndarray) -> float:
        """Deceleration available along a unit direction of foot ``foot``'s plane, m/s^2."""
        a = self.limits.acceleration[2 * foot : 2 * foot + 2]
        with np.errstate(divide="ignore"):
            caps = np.where(np.abs(direction) > 1e-12, a / np.abs(direction), np.inf)
        out = float(np.min(caps))
        if self.limits.foot_acceleration is not None:
            out = min(out, float(self.limits.foot_acceleration[foot]) * self._cos)
        return out

    @staticmethod
    def _vector(x: Any, n: int, name: str) -> np.ndarray:
        if type(x) is np.ndarray and x.shape == (n,) and x.dtype == np.float64:
            if not _k.all_finite(x):
                raise InvalidStateError(name, f"must be finite, got {x}")
            return x
        try:
            arr = np.ascontiguousarray(x, dtype=float).reshape(n)
        except (TypeError, ValueError) as exc:
            raise InvalidStateError(name, f"expected {n} numbers, got {x!r}") from exc
        if not np.all(np.isfinite(arr)):
            raise InvalidStateError(name, f"must be finite, got {arr}")
        return arr

    @property
    def last(self) -> StepReport | None:
        """What the last :meth:`step` did (``None`` before the first).

        Built on the first read after each tick from copies of that tick's buffers, so a
        report stays valid after later ticks; ticks that nobody inspects pay nothing for it.
        """
        if self._pending is not None:
            self._last = self._build_report(*self._pending)
            self._pending = None
        return self._last

    @property
    def last_status(self) -> str | None:
        """:attr:`StepReport.status` of the last :meth:`step` (``None`` before the first),
        without building the report."""
        return self._status

    @property
    def last_n_active(self) -> int:
        """:attr:`StepReport.n_active` of the last :meth:`step` (0 before the first), counted
        on the live buffers without building the report (one compiled call, no copies)."""
        if self._status is None:
            return 0
        qp = self._qp
        if not self._rows:
            return _k.count_active(
                self._f["x"], qp.lb, qp.ub, self._no_rows, self._no_bounds, self._no_bounds,
                ACTIVE_TOLERANCE, 1e-5,
            )  # fmt: skip
        return _k.count_active(self._f["x"], qp.lb, qp.ub, qp.A, qp.l, qp.u, ACTIVE_TOLERANCE, 1e-5)

    @property
    def previous_command(self) -> np.ndarray:
        """The last command (the reference of the acceleration limit), ``(n,)``."""
        return self._u_prev.copy()

    def reset(self, qdot: Any = None, motor_velocity: Any = None) -> None:
        """Set the previous command (default zeros; projected into the velocity box and the
        foot-speed polygons) and the lag model's motor velocity (default: equal to the
        command); warm starts are dropped."""
        n = self.n
        u = np.zeros(n) if qdot is None else self._vector(qdot, n, "qdot")
        u = np.clip(u, -self.limits.velocity, self.limits.velocity)
        if self.limits.foot_speed is not None:
            # into the inscribed polygon (it contains the disk of radius V cos(pi/K))
            feet = u.reshape(-1, 2)
            cap = self.limits.foot_speed * self._cos
            norms = np.linalg.norm(feet, axis=1)
            scale = np.where(norms > cap, cap / np.maximum(norms, 1e-300), 1.0)
            u = (feet * scale[:, None]).reshape(-1)
        v = u if motor_velocity is None else self._vector(motor_velocity, n, "v")
        self._u_prev[:] = u
        self._v_est[:] = v
        self._backend.reset()

    # ------------------------------------------------------------------ the tick

    def step(self, q: Any, pose: Pose, target: Pose, feedforward: Any = None) -> np.ndarray:
        """One control tick: the motor velocity command ``qdot`` (``(n,)``, m/s).

        Parameters
        ----------
        q
            Measured motor positions ``(n,)``, m.
        pose
            Measured platform pose.
        target
            Desired platform pose.
        feedforward
            Desired platform twist ``[omega; v_P]`` ``(6,)`` (rad/s, m/s), default zero.

        Raises
        ------
        InvalidStateError
            On malformed or non-finite inputs. A finite state never raises: kinematic or
            solver failures give the braking fallback (see the module docstring).
        """
        n = self.n
        if not (type(q) is np.ndarray and q.shape == (n,) and q.dtype == np.float64):
            q = self._vector(q, n, "q")
        if feedforward is None:
            ff = self._zero6
        elif (
            type(feedforward) is np.ndarray
            and feedforward.shape == (6,)
            and feedforward.dtype == np.float64
        ):
            ff = feedforward
        else:
            ff = self._vector(feedforward, 6, "feedforward")
        if not isinstance(pose, Pose) or not isinstance(target, Pose):
            raise InvalidStateError("pose", "pose and target must be screwkin.Pose instances")
        pp, pR, tp, tR = pose.position, pose.rotation, target.position, target.rotation
        if not (
            type(pp) is np.ndarray
            and type(tp) is np.ndarray
            and type(pR) is np.ndarray
            and type(tR) is np.ndarray
            and pp.shape == (3,)
            and tp.shape == (3,)
            and pR.shape == (3, 3)
            and tR.shape == (3, 3)
        ):
            raise InvalidStateError("pose", "pose and target must be single numeric poses")
        if self._q_ref is None:
            self._q_ref = self._vector(q, n, "q").copy()
            self._q_ref_buf[:] = self._q_ref

        # --- kinematics: the model's packed state vector, or evaluate() packed here ---
        why = ""
        kin = self._kin
        try:
            if self._state_vector is not None:
                kin = self._state_vector(pose, True)
                if type(kin) is not np.ndarray or kin.shape != (self._kin_size,):
                    raise ValueError(
                        f"state_vector returned shape {np.shape(kin)}, need ({self._kin_size},)"
                    )
            else:
                self._pack_state(self.model.evaluate(pose, gradients=True))
        except (ScrewkinError, ValueError, FloatingPointError) as exc:
            why = f"kinematics failed: {exc}"
            kin = self._kin

        # --- box, pose error, cost and rows in one compiled call ---
        code = _k.tick(
            pR, pp, tR, tp, q, ff, kin, not why, self._fb, self._qp.data, self._ci, self._flags
        )
        if code < 0:
            if code == _k.BAD_Q:
                raise InvalidStateError("q", f"must be finite, got {q}")
            if code == _k.BAD_FEEDFORWARD:
                raise InvalidStateError("feedforward", f"must be finite, got {ff}")
            return self._fallback(
                "kinematics: J_x singular or state not finite", rows=False, margins=True
            )
        if why:
            return self._fallback(why, rows=False, margins=False)
        res = self._backend.solve(self._qp)
        x = res.x
        if x is None:
            return self._fallback(f"solver: {res.status}", True, True, res.iterations)
        viol = _k.finish(x, self._fb, self._qp.data, self._ci)
        if not viol <= LIMIT_TOLERANCE:
            return self._fallback(
                f"solver: {res.status}, rows violated by {viol:.2e}", True, True, res.iterations
            )
        self._commit("relaxed" if code else "solved", res.status, res.iterations, True, True)
        return x

    def _pack_state(self, st: Any) -> None:
        """A :class:`KinematicState` into the packed vector ``_kin`` (raises ValueError on
        shapes that do not fit)."""
        n, nb = self.n, self.n_limbs + 1
        kin = self._kin
        o = n
        kin[o : o + 36].reshape(6, 6)[...] = st.Jx
        o += 36
        kin[o : o + 6 * n].reshape(6, n)[...] = st.Jq
        o += 6 * n
        kin[o : o + nb - 1] = st.inverse_margins
        kin[o + nb - 1] = st.forward_margin
        o += nb
        if st.margin_gradients is None:
            raise ValueError("evaluate(..., gradients=True) returned no margin gradients")
        kin[o : o + 6 * nb].reshape(nb, 6)[...] = st.margin_gradients

    def _build_report(
        self, status: str, solver_status: str, iterations: int, rows: bool, margins: bool
    ) -> StepReport:
        """The :class:`StepReport` of the last tick, from copies of its buffers."""
        n = self.n
        w = self._fb[self._work_start :].copy()
        seg = self._work
        flags = self._flags.copy()
        d = self._qp.data.copy()
        o = self._qp.offsets
        m = self._qp.m_rows
        lo, hi = d[o[2] : o[3]], d[o[3] : o[4]]
        snapshot = None
        if rows:
            snapshot = QPSnapshot(
                d[o[0] : o[1]].reshape(n, n),
                d[o[1] : o[2]],
                lo,
                hi,
                d[o[4] : o[5]].reshape(m, n),
                d[o[5] : o[6]],
                d[o[6] : o[7]],
                self._qp.labels,
            )
        names: tuple[str, ...] = ()
        if status != "solved":
            names = self._relaxed_names(flags[:n], flags[n:] if rows else None)

        def part(name: str) -> np.ndarray:
            a, b = seg[name]
            return w[a:b]

        return StepReport(
            qdot=part("x"),
            status=status,
            solver_status=solver_status,
            relaxed=names,
            desired_twist=part("xd"),
            twist=part("twist"),
            task_residual=part("residual"),
            margins=part("margins") if margins else np.zeros(0),
            iterations=iterations,
            qp=snapshot,
            box_lower=lo,
            box_upper=hi,
            box_sources=part("src").reshape(3, 2, n),
        )

    def _relaxed_names(self, relaxed_box: np.ndarray, relaxed_row: np.ndarray | None) -> tuple:
        names = [f"travel[{j}]" for j in np.flatnonzero(relaxed_box)]
        if relaxed_row is not None:
            names += [self._qp.labels[i] for i in np.flatnonzero(relaxed_row)]
        return tuple(dict.fromkeys(names))

    def _braking_command(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """Every axis brakes toward zero at the deceleration the dampers assume, then the box.

        ``u_j = sign(u_prev,j) max(|u_prev,j| - a_j dt, 0)`` with ``a_j`` the braking
        deceleration (both axes of a foot at once fit its acceleration polygon; shrinking each
        component keeps the velocity box and the symmetric speed polygon). Clipped into the
        box ``[lo, hi]`` (dampers) when that keeps every tier-1 limit.
        """
        up = self._u_prev
        step = self._brake_acc * self.dt
        u = np.sign(up) * np.maximum(np.abs(up) - step, 0.0)
        clipped = np.clip(u, lo, hi)
        if self._tier1_ok(clipped):
            return clipped
        return u

    def _tier1_ok(self, u: np.ndarray) -> bool:
        lim = self.limits
        tol = LIMIT_TOLERANCE
        if np.any(np.abs(u) > lim.velocity + tol):
            return False
        if np.any(np.abs(u - self._u_prev) > self._adt + tol):
            return False
        if self._poly_rows.stop > self._poly_rows.start:
            Ap = self._A_const[self._poly_rows]
            if self._poly_speed is not None and np.any(np.abs(Ap @ u) > self._poly_speed + tol):
                return False
            if self._poly_acc is not None and np.any(
                np.abs(Ap @ (u - self._u_prev)) > self._poly_acc + tol
            ):
                return False
        return True

    def _fallback(self, why: str, rows: bool, margins: bool, iterations: int = -1) -> np.ndarray:
        """The braking command (see :meth:`_braking_command`), committed and reported.

        ``rows``: this tick's QP rows (and ``M``) were assembled; ``margins``: the margins were
        evaluated; ``iterations``: the solver's, if it ran."""
        f = self._f
        u = self._braking_command(self._qp.lb, self._qp.ub)
        f["x"][:] = u
        if rows:
            f["twist"][:] = f["M"].reshape(6, self.n) @ u
        else:
            f["twist"][:] = 0.0
        f["residual"][:] = f["twist"] - f["xd"]
        self._u_prev[:] = u
        if self.motor_lag > 0:
            self._v_est[:] = u + (self._v_est - u) * self._lag_alpha
        # The backend keeps its warm start: dropping it after a tick that ran out of iterations
        # made the next tick start cold and fail the same way, forever (issue 5); backends drop
        # it themselves after failures that leave no usable iterate.
        self._commit("fallback", why, iterations, rows, margins)
        return u.copy()

    def _commit(
        self, status: str, solver_status: str, iterations: int, rows: bool, margins: bool
    ) -> None:
        """Record the tick's outcome for :attr:`last` (built when read) and the accessors."""
        self._pending = (status, solver_status, iterations, rows, margins)
        self._status = status
        self._rows = rows
