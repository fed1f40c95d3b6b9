"""The QP resolved-rate controller: one small QP per tick for the motor velocities.

Decision variable
-----------------
The motor velocities ``u = qdot`` (``n`` of them). With ``u`` as the variable every per-axis
limit (velocity, acceleration, travel damper) is a box, the cheapest constraint there is; the
platform twist follows from the velocity relation ``J_x xdot = J_q qdot`` as

.. math::  \\dot x = M u, \\qquad M = J_x^{-1} J_q ,

which is well defined wherever the forward margin is positive (the barrier keeps it so). A robot
with fewer than six degrees of freedom (:class:`~screwkin.manipulators.base.LowerMobility`, e.g.
:class:`~screwkin.manipulators.ThreeRPS`: ``J_x`` is ``n_dof x 6``) has its twists reciprocal to
its constraint wrenches, ``J_c xdot = 0`` (the wrench ``[f; m]`` gives the row ``[m; f]``); the
square system ``[J_x; J_c] xdot = [J_q u; 0]`` gives ``M = [J_x; J_c]^{-1} [J_q; 0]``, ``6 x n``,
whose range is the allowed twist space. The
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
For a lower-mobility robot the task is a least-squares one in the allowed twist space: ``M u``
can only reach the ``W``-orthogonal projection of ``xdot_d`` onto the range of ``M``, which
near a reachable target is the pose error itself to first order (the error of two poses on the
motion manifold is tangent to it), so the robot converges; the part of ``xdot_d`` it cannot
follow (the parasitic motion a target off the manifold asks for) stays in the residual.

Hard constraints (never slack)
------------------------------
Every limit of the :class:`~planner.limits.LimitSet` lowers itself into the row kinds of
:mod:`planner.limits.qp_rows` (its :meth:`~planner.limits.Limit.qp_rows`); the controller gathers
them per kind (:class:`planner.control.assembly.RowPlan`) and assembles each kind in one compiled
loop. A limit without a controller lowering (jerk) or that the model cannot hold (foot limits
without :class:`~screwkin.manipulators.base.PlanarFeet`) is refused at
construction with :class:`~planner.errors.UnsupportedLimitError`.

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

  With ``ControllerGains(barrier=None)`` (the default of the scenarios' closed loop) the
  barrier adapts to the deceleration the motors have: the closure allowed this tick is
  ``c = min(dt beta(d_eff; a_mu), d / 4)``, at least the floor ``5/s * dt * d``
  (:data:`~planner.control.settings.BARRIER_FLOOR_RATE`), with ``d = m - m_min``, ``beta`` the
  braking-consistent rate of the travel dampers and ``a_mu = kappa sum_j |(G M)_j| a_j`` the
  margin deceleration the axes' braking decelerations give through the row (axes pinned by
  their travel damper excluded; ``kappa = ControllerGains.barrier_braking``). The excess is
  reduced by what the margin still loses while the motors stop: the drift ``delta T^2 / 4``
  (``delta = -2 e / dt^2`` the margin's own acceleration along the last command, from the
  carried curvature ``e``, ``T`` the motors' stop time) and ``tau |rate|`` for a lag ``tau``.
  The row is then ``G M u >= (-c - min(e, 0)) / dt``; the guard's acceptance uses the same
  ``c``. When the barrier rows conflict jointly with the other rows (each alone is met in the
  box) they are dropped for a second solve, marked relaxed, and the guard's prediction alone
  decides. The row is linear in ``u`` but the margin is not:
  :mod:`planner.control.margin_guard` predicts the margins at the pose the command reaches
  (Newton-corrected, to ``O(|dt u|^4)``), holds the last tick's second-order change back in the
  row, re-solves with a secant-corrected bound when a prediction falls short, and rejects the
  command otherwise, so no ``"solved"`` or ``"relaxed"`` tick lets a margin below its bound
  (the guarantee and its assumptions are in that module's docstring).
* the platform speed ``|v_P| <= v_max`` (``PlatformBounds(speed_max=...)``) as the constant twist
  rows ``|n_k . (M u)_{3:6}| <= v_max c`` of a polyhedron inscribed in the ball
  (:func:`planner.limits.qp_rows.inscribed_polyhedron`; 16 rows, ``c = 0.923`` by default):
  conservative, it gives away at most 7.7 % of the speed (at its vertices none).
* the platform's path bounds (``PlatformBounds(z_min, z_max, tilt_max, spherical_cone)``) as
  discrete-time barriers on the twist, ``a_g . (M u) >= -c_g / dt`` for every excess ``g(x) >= 0``
  (height m, tilt and per-limb cone angles rad, gradient ``a_g`` exact at the pose; closure
  ``c_g`` as for the margin barriers), each command checked at the pose it reaches (exact for
  the angles' curvature, Newton-corrected near a bound) and corrected by re-solves, else the
  tick falls back (:mod:`planner.control.bounds`). A first tick whose measured pose is outside a
  bound raises :class:`~planner.errors.LimitViolationError`.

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
that keeps tier 1 (``StepReport.status == "fallback"``); with the margins known, the fallback is
the tier-1-feasible candidate with the best predicted margins (braking, or braking turned
toward the margin's ascent), so it does not coast through a margin bound
(:meth:`planner.control.margin_guard.MarginGuard.safest`). So :meth:`step` returns a
finite command and does not raise for any finite state.

Exactness --------- DAQP (the default) and the active-set solver solve to a primal tolerance of
``1e-10``; OSQP runs at ``eps = 1e-7`` (see :class:`planner.control.backends.OsqpSettings`).
The general rows are sent backed off by ``1e-6 (1 + |bound| + |row|_1)`` and the solution is
clipped to the box rows, so every hard limit holds to ``1e-9`` (checked each tick: a solution
that breaks a true bound by more than ``1e-9`` is replaced by the fallback).

Budget of a tick
----------------
Each backend has an iteration budget (DAQP ``iter_limit = 200``, OSQP ``max_iter`` plus its
retries); a tick that spends it without an answer that passes the hard-limit check returns the
fallback command above, which holds every tier-1 limit, with ``status == "fallback"`` and the
reason (the solver status, "iteration budget spent" for DAQP) in :attr:`StepReport.solver_status`.

Cost of a tick
--------------
:meth:`ResolvedRateController.step` allocates nothing but the command it returns: every
per-tick array is a segment of buffers preallocated at construction, the assembly before the
solve and the check after it are one compiled call each (:mod:`planner.control._kernel`, one
loop per row kind; the buffers' layout is :mod:`planner.control.layout`), the kinematics come
packed from the model's ``state_vector`` when it is a
:class:`~screwkin.manipulators.base.PackedState` (else ``evaluate`` is packed), and
:attr:`ResolvedRateController.last` builds its :class:`StepReport` from copies of the buffers
only when it is read. A loop that needs only the status and the number of active
constraints each tick reads :attr:`~ResolvedRateController.last_status` and
:attr:`~ResolvedRateController.last_n_active`, which count on the live buffers (one compiled
call, no report).

With ``solver="active-set"`` (the compiled dual active-set solver of
:mod:`planner.control.active_set`) on a model with a compiled kinematics kernel
(:func:`planner.control.kinematics.kernel_of`: the Tsai-Tahmasebi robot) and no force rows,
the whole tick, from the measured pose's kinematics through the solve, the margin guard's
prediction and corrections to the commit, is one compiled call
(:func:`planner.control._fused.fused_step`, the same kernels in the same order); only the
input checks, the rare fallback and the report stay in Python. Its commands equal those of the
path that calls the solver from Python (and DAQP's, to its tolerance).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from screwkin._compiled.braking import braking_into
from screwkin.dynamics import GRAVITY, PlatformInertia
from screwkin.errors import ScrewkinError
from screwkin.manipulators.base import ParallelManipulator
from screwkin.pose import Pose
from screwkin.screw import DELTA

from ..errors import InvalidLimitsError, InvalidStateError, LimitViolationError, PlannerError
from ..limits import LimitSet, MotorLimits, PlatformBounds, SingularityMargin
from ..limits.force import dynamics_of
from ..limits.qp_rows import QPContext
from . import _fused
from . import _kernel as _k
from .assembly import RowPlan, tick_layout
from .backends import ActiveSetBackend, OsqpSettings, QPBackend, make_backend
from .bounds import O_CORRECTIONS, BoundRows
from .bounds import assemble as _assemble_bounds
from .kinematics import KERNEL_NONE, KinematicsReader
from .layout import F
from .margin_guard import MarginGuard
from .qp import DenseQP
from .report import ACTIVE_TOLERANCE, ROW_ACTIVE_TOLERANCE, StepReport, build_report
from .settings import BARRIER_FLOOR_RATE, ControllerGains, TaskWeights

__all__ = [
    "AssemblyModeLostError",
    "ControllerGains",
    "ResolvedRateController",
    "StepReport",
    "TaskWeights",
    "braking_velocity",
]

#: Tolerance on true bounds below which a solution is accepted (units of each constraint).
LIMIT_TOLERANCE = 1e-9
#: The dtype of a float64 array and the shape of a twist (the cheap checks of ``step``).
_FLOAT64 = np.dtype(np.float64)
_SHAPE6 = (6,)
#: The fused tick's codes of a platform-bound fallback.
_BOUND_CODES = (_fused.FALLBACK_BOUND, _fused.FALLBACK_BOUND_SOLVE, _fused.FALLBACK_BOUND_MARGIN)


class AssemblyModeLostError(PlannerError):
    """:meth:`ResolvedRateController.step_from_motors` lost the robot's assembly mode (the
    forward kinematics from the last pose did not converge)."""


def braking_velocity(d: Any, a: Any, dt: float) -> Any:
    """Largest velocity toward a limit ``d`` away that can still stop before it, m/s.

    .. math::  \\beta(d) = \\mathrm{sign}(d)\\big(\\sqrt{a^2 dt^2 + 2 a |d|} - a\\,dt\\big),

    the root of ``u dt + u^2 / (2 a) = d`` for ``d >= 0`` (one tick at ``u``, then braking at
    ``a``), mirrored for ``d < 0`` (beyond the limit: the result is negative, i.e. head back).
    ``d`` in m (``inf`` allowed), ``a`` in m/s^2 (broadcast against ``d``), ``dt`` in s. The
    formula is :func:`screwkin._compiled.braking.braking`, the one the tick kernel uses.
    """
    d_arr, a_arr = np.broadcast_arrays(np.asarray(d, dtype=float), np.asarray(a, dtype=float))
    out = np.empty(d_arr.shape)
    braking_into(
        np.ascontiguousarray(d_arr).reshape(-1),
        np.ascontiguousarray(a_arr).reshape(-1),
        float(dt),
        out.reshape(-1),
    )
    return out


def _check_number(value: Any, name: str, what: str, positive: bool) -> float:
    ok = isinstance(value, (int, float)) and math.isfinite(value)
    if not ok or value < 0 or (positive and value == 0):
        raise InvalidLimitsError(name, f"must be {what}, got {value!r}")
    return float(value)


class ResolvedRateController:
    """QP resolved-rate controller of a parallel manipulator (see the module docstring).

    Parameters
    ----------
    model
        A :class:`screwkin.manipulators.base.ParallelManipulator` with six motors, or one with
        :class:`~screwkin.manipulators.base.LowerMobility` (``n_motors`` actuated rows plus
        ``6 - n_dof`` constraint wrenches, six in all). The controller calls
        ``model.state_vector(pose, True)`` once per tick if the model is a
        :class:`~screwkin.manipulators.base.PackedState` (the packed state of
        :class:`planner.control.layout.KinLayout`), else ``model.evaluate(pose, gradients=True)``
        (and ``constraint_wrenches`` for a lower-mobility model).
    limits
        Motor limits (scalars, or one value per motor).
    margin
        Lower bounds on the inverse and forward margins (``None``: no barriers).
    dt
        Control period, s.
    solver
        ``"active-set"`` (the default: the compiled dual active-set solver of
        :mod:`planner.control.active_set`, warm-started from the last working set, and the
        whole tick in one compiled call where the model allows it, see "Cost of a tick"; on
        the step-target workload of ``benchmarks/bench_rrc.py`` it gives DAQP's solutions to
        1e-13 in at most 22 iterations, never falls back, at a median tick of 28 us against
        68 us and a p99.9 of 65 us against 133 us with DAQP), ``"daqp"`` (direct, warm-started
        from the last active set: at most 24 iterations there; OSQP reaches its 4000 + 4000
        iteration cap),
        ``"osqp"`` (persistent workspace;
        :class:`~planner.control.backends.OsqpSettings`), or any installed
        ``qpsolvers`` backend name (also as ``"qpsolvers:<name>"``, which forces the generic
        path for OSQP/DAQP too).
    gains, weights
        :class:`ControllerGains` and :class:`TaskWeights`.
    bounds
        :class:`~planner.limits.PlatformBounds`: the platform speed as twist rows, the height,
        tilt and spherical-joint cone (robots with feet on the base plane:
        :func:`~planner.limits.pose_rows.cone_points`) as barrier rows checked at the
        predicted pose (:mod:`planner.control.bounds`).
    q_ref
        Posture reference ``(n,)`` for the posture task (default: the first measured ``q``).
    motor_lag
        Time constant ``tau`` (s) of the motors' first-order response to the command, or 0.
    foot_polygon_sides
        Sides ``K`` (even, >= 4) of the polygons that replace the foot speed/acceleration disks.
    platform_speed_level
        Level of the platform-speed polyhedron
        (:func:`planner.limits.qp_rows.inscribed_polyhedron`).
    osqp_settings
        :class:`planner.control.backends.OsqpSettings` for the OSQP backend.
    warmup
        A reachable pose: :meth:`warmup` runs there at construction.
    inertia, gravity, carriage_mass
        The platform with its payload (:class:`screwkin.PlatformInertia`), gravity (m/s^2)
        and carriage masses (kg) for the motor force limits, held as tier-2 twist rows
        linear in ``u`` (:meth:`planner.limits.force.ForceLimit.qp_rows`); a force limit
        without ``inertia`` is refused by name.

    Raises
    ------
    InvalidLimitsError
        On a bad ``dt``, gains, weights, solver name, or limits that do not fit the model.
    InvalidArgumentError
        On a model that is not a parallel manipulator this controller can map to twists.
    UnsupportedLimitError
        On a limit the model or the controller cannot hold, naming both.
    """

    def __init__(
        self,
        model: ParallelManipulator,
        limits: MotorLimits,
        margin: SingularityMargin | None,
        dt: float,
        solver: str = "active-set",
        gains: ControllerGains | None = None,
        weights: TaskWeights | None = None,
        *,
        bounds: PlatformBounds | None = None,
        q_ref: Any = None,
        motor_lag: float = 0.0,
        foot_polygon_sides: int = 16,
        platform_speed_level: int = 1,
        osqp_settings: OsqpSettings | None = None,
        warmup: Pose | None = None,
        inertia: PlatformInertia | None = None,
        gravity: Any = GRAVITY,
        carriage_mass: Any = None,
    ) -> None:
        self._kinematics = KinematicsReader(model)
        self._state_vector = self._kinematics.packed
        self._kin = self._kinematics.buffer
        self.dt = _check_number(dt, "dt", "a positive number of seconds", positive=True)
        self.motor_lag = _check_number(motor_lag, "motor_lag", ">= 0 s", positive=False)
        if not (isinstance(foot_polygon_sides, int) and foot_polygon_sides >= 4):
            raise InvalidLimitsError("foot_polygon_sides", "must be an even integer >= 4")
        if foot_polygon_sides % 2:
            raise InvalidLimitsError("foot_polygon_sides", "must be even (symmetric polygon)")
        self.limit_set = LimitSet.build(
            model, limits, margin, bounds, formulation="control",
            dynamics=dynamics_of(inertia, gravity, carriage_mass),
        )  # fmt: skip
        self.model = model
        self.limits = self.limit_set.motor
        self.margin = margin
        self.bounds = bounds
        self.gains = gains or ControllerGains()
        self.weights = weights or TaskWeights()
        self.n = int(model.n_motors)
        self.n_limbs = int(model.n_limbs)
        self.foot_polygon_sides = foot_polygon_sides
        self._q_ref = None if q_ref is None else self._vector(q_ref, self.n, "q_ref")
        self._lag_alpha = math.exp(-self.dt / self.motor_lag) if self.motor_lag > 0 else 0.0
        barrier = self.gains.barrier
        rate = BARRIER_FLOOR_RATE if barrier is None else barrier
        self._gamma = min(1.0, rate * self.dt)
        ctx = QPContext(
            model,
            self.n,
            self.dt,
            foot_polygon_sides,
            self.limits.velocity,
            self.limits.acceleration,
            self.limits.foot_speed,
            self.limits.foot_acceleration,
            platform_speed_level,
        )
        self.rows = RowPlan.from_limits(self.limit_set, ctx)
        self._qp = DenseQP(self.n, self.rows.pattern(), self.rows.labels)
        self._qp.A[:] = self.rows.constant_rows()
        self.solver_name = solver
        self._backend: QPBackend = make_backend(solver, self._qp, osqp_settings)
        self._layout = tick_layout(
            self.rows, self._qp, self.gains, self.weights, margin, self.n_limbs,
            self.dt, self.motor_lag, self._gamma, LIMIT_TOLERANCE,
        )  # fmt: skip
        # the margin barriers and their stop-point rows (dropped together, see _drop_barriers)
        self._barrier_rows = np.concatenate(
            [np.flatnonzero(self.rows.twist_index >= 0), np.arange(self.rows.m)[self.rows.stop]]
        )
        #: The platform's path bounds (height, tilt, cones; :mod:`planner.control.bounds`).
        self._bounds = BoundRows(
            self.rows.bound_table, self.rows.labels[self.rows.bound], self.rows.bound.start,
            self._kinematics,
        )  # fmt: skip
        self._bounds_checked = False
        self._guard: MarginGuard | None = None
        if self.rows.n_twist and bool(np.any(self.rows.twist_index >= 0)):
            self._guard = MarginGuard(
                self._kinematics, self._layout.fb, self._layout.ci, self._qp.data
            )
        # the whole tick in one compiled call where the kinematics and the solver are compiled
        self._fused: _fused.FusedTick | None = None
        if (
            isinstance(self._backend, ActiveSetBackend)
            and self._kinematics.kernel != KERNEL_NONE
            and not self.rows.force_rows
        ):
            self._fused = _fused.FusedTick(
                self._kinematics, self._backend, self._layout.ci, self._guard
            )
        self._init_tick_state()
        self._pose_est: Pose | None = None
        if warmup is not None:
            self.warmup(warmup)

    # ------------------------------------------------------------------ construction

    def _init_tick_state(self) -> None:
        """The views and records a tick updates."""
        lay = self._layout
        self._fb, self._ci = lay.fb, lay.ci
        self._flags = np.zeros(self.n + self.rows.m, dtype=np.bool_)
        self._u_prev, self._v_est = lay.view(F.U_PREV), lay.view(F.V_EST)
        self._q_ref_buf = lay.view(F.Q_REF)
        if self._q_ref is not None:
            self._q_ref_buf[:] = self._q_ref
        self._x = lay.view(F.XS)
        self._zero6 = np.zeros(6)
        self._shape_n = (self.n,)
        self._no_rows = np.zeros((0, self.n))
        self._no_bounds = np.zeros(0)
        # The report of the last tick is built when ``last`` is read (see ``last``).
        self._last: StepReport | None = None
        self._pending: tuple[str, str, int, bool, bool] | None = None
        # What the cheap accessors ``last_status`` / ``last_n_active`` need of the last tick.
        self._status: str | None = None
        self._iterations = -1
        self._rows_built = False
        # the buffers the fused tick takes after the tick's inputs, in its argument order
        # (:func:`planner.control._fused.fused_step`)
        f = self._fused
        self._fused_args: tuple[np.ndarray, ...] = (
            ()
            if f is None
            else (
                self._fb, self._qp.data, self._ci, self._flags, f.fw, f.iw, f.state,
                self._bounds.bw,
            )
        )  # fmt: skip

    # ------------------------------------------------------------------ accessors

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
            self._last = build_report(
                self._layout, self.rows, self._qp, self._flags, *self._pending
            )
            self._pending = None
        return self._last

    @property
    def last_status(self) -> str | None:
        """:attr:`StepReport.status` of the last :meth:`step` (``None`` before the first),
        without building the report."""
        return self._status

    @property
    def last_iterations(self) -> int:
        """Solver iterations of the last :meth:`step` (all solves of the tick; -1 when the
        solver did not run or does not count), without building the report."""
        return self._iterations

    @property
    def last_n_active(self) -> int:
        """:attr:`StepReport.n_active` of the last :meth:`step` (0 before the first), counted
        on the live buffers without building the report (one compiled call, no copies)."""
        if self._status is None:
            return 0
        qp = self._qp
        if not self._rows_built:
            return _k.count_active(
                self._x, qp.lb, qp.ub, self._no_rows, self._no_bounds, self._no_bounds,
                ACTIVE_TOLERANCE, ROW_ACTIVE_TOLERANCE,
            )  # fmt: skip
        return _k.count_active(
            self._x, qp.lb, qp.ub, qp.A, qp.l, qp.u, ACTIVE_TOLERANCE, ROW_ACTIVE_TOLERANCE
        )

    @property
    def previous_command(self) -> np.ndarray:
        """The last command (the reference of the acceleration limit), ``(n,)``."""
        return self._u_prev.copy()

    def reset(self, qdot: Any = None, motor_velocity: Any = None) -> None:
        """Set the previous command (default zeros; clipped into the order-1 box, then scaled
        into the order-1 constant rows, e.g. the foot-speed polygons) and the lag model's motor
        velocity (default: equal to the command); warm starts are dropped."""
        n, rows = self.n, self.rows
        u = np.zeros(n) if qdot is None else self._vector(qdot, n, "qdot")
        u = rows.project_velocity(u)
        v = u if motor_velocity is None else self._vector(motor_velocity, n, "v")
        self._u_prev[:] = u
        self._v_est[:] = v
        self._backend.reset()
        if self._guard is not None:
            self._guard.reset()
        self._bounds_checked = False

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
            On malformed or non-finite inputs. A finite state never raises (but see below):
            kinematic or solver failures give the braking fallback (see the module docstring).
        LimitViolationError
            On the first tick after construction or :meth:`reset` when the measured pose is
            outside a platform bound (height, tilt, cone); later ticks recover a lost bound.
        """
        n = self.n
        # the checks of the common case first, cheap ones (``dtype is``: float64's own dtype
        # object; any other passes through the conversion of ``_vector``)
        if not (type(q) is np.ndarray and q.shape == self._shape_n and q.dtype is _FLOAT64):
            q = self._vector(q, n, "q")
        if feedforward is None:
            ff = self._zero6
        elif (
            type(feedforward) is np.ndarray
            and feedforward.shape == _SHAPE6
            and feedforward.dtype is _FLOAT64
        ):
            ff = feedforward
        else:
            ff = self._vector(feedforward, 6, "feedforward")
        if not isinstance(pose, Pose) or not isinstance(target, Pose):
            raise InvalidStateError("pose", "pose and target must be screwkin.Pose instances")
        pp, pR, tp, tR = pose.position, pose.rotation, target.position, target.rotation
        # a numeric Pose holds float64 arrays (..., 3) and (..., 3, 3) of one batch shape, so a
        # one-dimensional position makes a single pose
        if not (
            type(pp) is np.ndarray
            and type(tp) is np.ndarray
            and type(pR) is np.ndarray
            and type(tR) is np.ndarray
            and pp.ndim == 1
            and tp.ndim == 1
        ):
            raise InvalidStateError("pose", "pose and target must be single numeric poses")
        if self._q_ref is None:
            self._q_ref = self._vector(q, n, "q").copy()
            self._q_ref_buf[:] = self._q_ref
        if not self._bounds_checked:
            self._check_start(pose)

        fused = self._fused
        if fused is not None:
            code = _fused.fused_step(pR, pp, tR, tp, q, ff, *self._fused_args)
            if code >= 0:
                if self._guard is not None:
                    self._guard.corrections = fused.corrections
                self._commit(
                    "relaxed" if code else "solved", "solved", fused.iterations, True, True
                )
                return fused.x.copy()
            if code != _fused.KIN_FAILED:
                return self._fused_outcome(code, q, pose, ff)
            # the measured pose could not be evaluated (nothing was written): the path below
            # names the model's error and falls back

        why = ""
        kin = self._kin
        try:
            sv = self._state_vector
            if sv is not None:  # the packed path inline: the tick's hottest call
                kin = sv(pose, True)
                if type(kin) is not np.ndarray or kin.shape != self._kin.shape:
                    kin = self._kin
                    raise ValueError(f"state_vector returned the wrong shape, need {kin.shape}")
            else:
                kin = self._kinematics(pose)
            if self.rows.force_rows:
                self._force_rows(pose, kin)
        except (ScrewkinError, ValueError, FloatingPointError) as exc:
            why = f"kinematics failed: {exc}"
            kin = self._kin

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
        bounds = self._bounds
        if bounds:
            code += _assemble_bounds(
                pR, pp, self._fb, self._qp.data, self._ci, self._flags, bounds.bw
            )
        guard = self._guard
        if guard is not None:
            guard.begin(q, pose)
        res = self._backend.solve(self._qp)
        x, iterations = res.x, res.iterations
        if x is None and guard is not None:
            # the barrier rows conflict jointly with the other rows (each alone was met inside
            # the box): drop them and let the margin guard's prediction decide
            code += self._drop_barriers()
            res = self._backend.solve(self._qp)
            iterations += max(res.iterations, 0)
            x = res.x
        if x is None:
            return self._fallback(f"solver: {res.status}", True, True, iterations, q, pose)
        if guard is not None:
            guard.corrections = 0
            while True:
                viol = _k._clip_check(x, self._fb, self._qp.data, self._ci)
                if not viol <= LIMIT_TOLERANCE:
                    break
                short = guard.shortfall(q, pose, x)
                if short <= 0.0:
                    break
                if guard.corrections >= guard.max_corrections or not guard.correct(x):
                    return self._fallback(
                        f"margin: predicted {short:.2e} short of the barrier after "
                        f"{guard.corrections} corrections",
                        True, True, iterations, q, pose,
                    )  # fmt: skip
                guard.corrections += 1
                res = self._backend.solve(self._qp)
                iterations += max(res.iterations, 0)
                x = res.x
                if x is None:
                    return self._fallback(
                        f"solver: {res.status} (margin correction)", True, True, iterations, q,
                        pose,
                    )  # fmt: skip
        if bounds:
            x, iterations, why = self._hold_bounds(q, pose, x, iterations)
            if x is None:
                return self._fallback(why, True, True, iterations, q, pose)
        viol = _k.finish(x, self._fb, self._qp.data, self._ci)
        if not viol <= LIMIT_TOLERANCE:
            return self._fallback(
                f"solver: {res.status}, rows violated by {viol:.2e}", True, True, iterations, q,
                pose,
            )  # fmt: skip
        if guard is not None:
            guard.accept(x)
        self._commit("relaxed" if code else "solved", res.status, iterations, True, True)
        return x

    def _fused_outcome(self, code: int, q: np.ndarray, pose: Pose, ff: np.ndarray) -> np.ndarray:
        """What :meth:`step` does on a negative code of the fused tick
        (:func:`planner.control._fused.fused_step`): the same errors and fallbacks, with the
        same reasons, as the path with the solver called from Python."""
        f = self._fused
        assert f is not None
        if code == _k.BAD_Q:
            raise InvalidStateError("q", f"must be finite, got {q}")
        if code == _k.BAD_FEEDFORWARD:
            raise InvalidStateError("feedforward", f"must be finite, got {ff}")
        if code == _k.KIN_SINGULAR:
            return self._fallback(
                "kinematics: J_x singular or state not finite", rows=False, margins=True
            )
        its = f.iterations
        if code == _fused.FALLBACK_SOLVER:
            why = f"solver: {f.status}"
        elif code == _fused.FALLBACK_MARGIN:
            why = (
                f"margin: predicted {f.shortfall:.2e} short of the barrier after "
                f"{f.corrections} corrections"
            )
        elif code == _fused.FALLBACK_CORRECTION_SOLVE:
            why = f"solver: {f.status} (margin correction)"
        elif code in _BOUND_CODES:
            why = self._bound_reason(code, f.status)
        else:
            why = f"solver: {f.status}, rows violated by {f.violation:.2e}"
        if self._guard is not None and code != _fused.FALLBACK_SOLVER:
            # the guard's loop ran (the other path counts from there)
            self._guard.corrections = f.corrections
        return self._fallback(why, True, True, its, q, pose)

    def _check_start(self, pose: Pose) -> None:
        """Refuse a first tick (after construction or :meth:`reset`) whose measured pose is
        outside a platform bound: the bound rows recover a bound lost on the way, but a start
        outside one is the caller's error.

        Raises
        ------
        LimitViolationError
            Naming every bound the pose breaks and by how much.
        """
        broken = self._bounds.violations(pose) if self._bounds else []
        if broken:
            raise LimitViolationError("start pose (platform bounds)", broken)
        self._bounds_checked = True

    def _hold_bounds(
        self, q: np.ndarray, pose: Pose, x: np.ndarray, iterations: int
    ) -> tuple[np.ndarray | None, int, str]:
        """The platform bounds' check of the command ``x`` at the pose it reaches and its
        secant corrections (:mod:`planner.control.bounds`), with the margins checked again
        after each re-solve; ``(command, iterations, "")``, or ``(None, iterations, why)``
        for the fallback. The fused tick runs the same steps
        (:func:`planner.control._fused._hold_bounds`)."""
        b, guard, qd = self._bounds, self._guard, self._qp.data
        b.bw[O_CORRECTIONS] = 0
        corrections = 0
        while True:
            if not _k._clip_check(x, self._fb, qd, self._ci) <= LIMIT_TOLERANCE:
                return x, iterations, ""  # the final check rejects it
            if b.check(q, pose, x, self._fb, self._ci) <= 0.0:
                return x, iterations, ""
            if corrections >= b.max_corrections or not b.correct(x, self._fb, qd, self._ci):
                return None, iterations, self._bound_reason(_fused.FALLBACK_BOUND, "")
            corrections += 1
            b.bw[O_CORRECTIONS] = corrections
            res = self._backend.solve(self._qp)
            iterations += max(res.iterations, 0)
            if res.x is None:
                why = self._bound_reason(_fused.FALLBACK_BOUND_SOLVE, res.status)
                return None, iterations, why
            x = res.x
            if (
                guard is not None
                and _k._clip_check(x, self._fb, qd, self._ci) <= LIMIT_TOLERANCE
                and guard.shortfall(q, pose, x) > 0.0
            ):
                why = self._bound_reason(_fused.FALLBACK_BOUND_MARGIN, "")
                return None, iterations, why

    def _bound_reason(self, code: int, status: str) -> str:
        """The fallback reason of a platform-bound code of :mod:`planner.control._fused`."""
        b = self._bounds
        n = int(b.bw[O_CORRECTIONS])
        if code == _fused.FALLBACK_BOUND:
            return (
                f"platform bound: predicted {b.shortfall:.2e} short of its threshold after "
                f"{n} corrections"
            )
        if code == _fused.FALLBACK_BOUND_SOLVE:
            return f"solver: {status} (platform-bound correction)"
        return f"margin: predicted short of the barrier after {n} platform-bound corrections"

    def _force_rows(self, pose: Pose, kin: np.ndarray) -> None:
        """Rewrite the force limits' twist rows for this tick
        (:class:`~planner.limits.qp_rows.ForceRows`) at ``pose``, about the last command's
        twist, with the statics map ``J_q^T J_F^{-T} Delta`` of the tick's square velocity
        system ``J_F xdot = [J_q u; 0]`` (its constraint rows give the reactions, which need
        no motor force)."""
        lay = self._layout
        C, lo, hi = lay.view(F.TWIST_C).reshape(-1, 6), lay.view(F.TWIST_LO), lay.view(F.TWIST_HI)
        prev = lay.view(F.TWIST).copy()
        Jx, Jq, _, _ = self._kinematics.layout.views(kin)
        T = Jq.T @ np.linalg.solve(Jx.T, DELTA)
        for r0, rows in self.rows.force_rows:
            assert rows.at is not None
            c, lower, upper = rows.at(pose, prev, T)
            r1 = r0 + len(lower)
            C[r0:r1], lo[r0:r1], hi[r0:r1] = c, lower, upper

    def _drop_barriers(self) -> int:
        """Send the margin barrier rows and their stop-point rows without a lower bound (marked
        relaxed; the guard's acceptance, which keeps the barriers' thresholds and the stop
        rows' goals, decides on them); returns how many were dropped."""
        rows = self._barrier_rows
        self._qp.l[rows] = -np.inf
        self._layout.view(F.TRUE_L)[rows] = -np.inf
        self._flags[self.n + rows] = True
        return len(rows)

    def step_from_motors(
        self, q_measured: Any, target: Pose, feedforward: Any = None, *, guess: Pose | None = None
    ) -> np.ndarray:
        """One tick from motor readings alone: the pose is the forward kinematics of
        ``q_measured`` started from the last tick's pose (or ``guess`` on the first call, or to
        re-seed), so the assembly mode is kept from tick to tick; then :meth:`step`.

        Raises
        ------
        AssemblyModeLostError
            When the forward kinematics from the last pose does not converge (the motors moved
            too far in one tick, or the robot passed a singularity): re-seed with ``guess``.
        InvalidStateError
            On the first call without ``guess``, or malformed inputs.
        """
        seed = guess if guess is not None else self._pose_est
        if seed is None:
            raise InvalidStateError(
                "guess", "the first step_from_motors call needs guess=<pose near the robot's>"
            )
        q = self._vector(q_measured, self.n, "q_measured")
        try:
            pose = self.model.forward_kinematics(q, seed)
        except ScrewkinError as exc:
            raise AssemblyModeLostError(
                f"forward kinematics from the last pose failed ({exc}); the assembly mode is "
                "lost: re-seed with step_from_motors(..., guess=<pose>)"
            ) from exc
        self._pose_est = pose
        return self.step(q, pose, target, feedforward)

    @property
    def pose_estimate(self) -> Pose | None:
        """The pose :meth:`step_from_motors` computed last (``None`` before)."""
        return self._pose_est

    def warmup(self, pose: Pose) -> None:
        """Run the one-time work of every path a tick can take at ``pose``, then put the
        controller back as it was (the solver restarting cold), so no tick compiles or sets
        anything up. Called at construction with ``warmup=<pose>``. The first real tick still
        costs more than later ones by work of its own: from rest its QP builds its working set
        from empty, and the CPU caches hold the construction's work (measured in
        ``benchmarks/bench_rrc.py``'s step episodes: 81-86 us against a median tick of 30-31 us).

        The one-time work is the compilation (or the load from numba's cache) of every compiled
        kernel a tick can reach and the solver's first setup and factorisation. A tick toward
        ``pose`` itself runs the assembly, the solve, the margin guard's prediction and the
        acceptance; the margin guard then calls its other kernels on scratch copies
        (:meth:`~planner.control.margin_guard.MarginGuard.warmup`: second Newton step, secant
        correction, margin-ascent fallback); the braking fallback, the active-count and report
        accessors and the forward kinematics of :meth:`step_from_motors` run once each.
        With the fused tick (``solver="active-set"``, :mod:`planner.control._fused`) the tick
        runs once fused and once on the path that calls the solver from Python, which a fused
        controller takes when the compiled kernel cannot evaluate the measured pose.
        Afterwards the float buffer, the QP data and the margin guard's arrays
        (:attr:`~planner.control.margin_guard.MarginGuard.tick_state`: the warm-up's accepted
        prediction would otherwise be held against the first real tick) are restored from
        copies taken before, the posture reference and the pose estimate are put back and the
        backend restarts from its cold start (:meth:`~planner.control.backends.QPBackend.
        restart`, which keeps a workspace's setup), so the commands of a warmed controller are
        those of a fresh one, bit for bit.

        Raises
        ------
        screwkin.errors.ScrewkinError
            When ``pose`` is not reachable.
        """
        q = np.asarray(self._kinematics(pose)[: self.n], dtype=float).copy()
        fb, qd = self._fb.copy(), self._qp.data.copy()
        guard = self._guard
        kept = [] if guard is None else [a.copy() for a in guard.tick_state]
        q_ref, pose_est, checked = self._q_ref, self._pose_est, self._bounds_checked
        self._bounds_checked = False
        self.step(q, pose, pose)
        _ = self.last_n_active, self.last
        fused = self._fused
        if fused is not None:
            # the path with the solver called from Python, which a fused controller takes on
            # a tick whose measured pose the compiled kernel cannot evaluate
            self._fused = None
            try:
                self.step(q, pose, pose)
            finally:
                self._fused = fused
        if self._guard is not None:
            self._guard.warmup(q, pose, self._x.copy())
        if self._bounds:
            self._bounds.warmup(q, pose, self._x.copy(), self._fb, self._qp.data, self._ci)
        self._fallback("warm-up", True, True, -1, q, pose)
        _ = self.last_n_active, self.last
        self._fallback("warm-up", False, False)
        _ = self.last_n_active
        self.model.forward_kinematics(q, pose)
        self._fb[:] = fb
        self._qp.data[:] = qd
        if guard is not None:
            for live, saved in zip(guard.tick_state, kept, strict=True):
                live[:] = saved
        self._q_ref, self._pose_est, self._bounds_checked = q_ref, pose_est, checked
        self._backend.restart()
        if self._guard is not None:
            self._guard.corrections = 0
        self._init_tick_state()

    # ------------------------------------------------------------------ reports and fallback

    def _fallback(
        self,
        why: str,
        rows: bool,
        margins: bool,
        iterations: int = -1,
        q: np.ndarray | None = None,
        pose: Pose | None = None,
    ) -> np.ndarray:
        """The braking command (:meth:`RowPlan.braking_command`), or with the rows and the
        state known and barriers present the candidate with the best predicted margins
        (:meth:`planner.control.margin_guard.MarginGuard.safest`), committed and reported.

        ``rows``: this tick's QP rows (and ``M``) were assembled; ``margins``: the margins were
        evaluated; ``iterations``: the solver's, if it ran."""
        lay = self._layout
        u = self.rows.braking_command(self._u_prev, self.dt, self._qp.lb, self._qp.ub)
        if rows and margins and self._guard is not None and q is not None and pose is not None:
            u = self._guard.safest(q, pose, u)
        self._x[:] = u
        twist, xd = lay.view(F.TWIST), lay.view(F.XD)
        if rows:
            twist[:] = lay.view(F.M).reshape(6, self.n) @ u
        else:
            twist[:] = 0.0
        lay.view(F.RESIDUAL)[:] = twist - xd
        self._u_prev[:] = u
        if self.motor_lag > 0:
            self._v_est[:] = u + (self._v_est - u) * self._lag_alpha
        # The backend keeps its warm start: dropping it after a tick that ran out of iterations
        # made the next tick start cold and fail the same way, forever; backends drop
        # it themselves after failures that leave no usable iterate.
        self._commit("fallback", why, iterations, rows, margins)
        return u.copy()

    def _commit(
        self, status: str, solver_status: str, iterations: int, rows: bool, margins: bool
    ) -> None:
        """Record the tick's outcome for :attr:`last` (built when read) and the accessors."""
        self._pending = (status, solver_status, iterations, rows, margins)
        self._status = status
        self._iterations = iterations
        self._rows_built = rows
