"""The platform's path bounds (height, tilt, spherical-joint cone) as hard rows of the
controller's QP, and the exact one-tick check of the command against them.

Each bound is an excess ``g(x) >= 0`` of the pose (:mod:`planner.limits.pose_rows`: m for the
height, rad for the smoothed tilt and cone angles) whose rate under the twist is ``g_dot = a .
xi`` with ``a`` exact at the pose. The controller holds it, every tick, as the discrete-time
barrier on the twist the command produces through ``M``,

.. math::  g + dt\\, a \\cdot (M u) \\ge g - c, \\qquad\\text{i.e.}\\qquad a^T M\\, u \\ge -c / dt ,

a tier-2 row of the general rows (relaxed to the best the box allows only when the box cannot
meet it, like the travel dampers), with the closure ``c`` this tick allows: the
braking-consistent closure of the adaptive margin barrier (:func:`planner.control._kernel.
barrier_closure` at the deceleration ``kappa sum_j |(a^T M)_j| a_j`` the axes' braking gives the
bound, ``kappa = BRAKING_SHARE * ControllerGains.barrier_braking``; at most a quarter of ``g``),
at least ``gamma g`` (``gamma = ControllerGains.barrier dt``, or the floor rate 5/s with the
adaptive barrier). A relaxed row asks for most of the box's reach (:data:`RELAXED_REACH`), and
its check asks for what it promises to first order, ``g + dt l_r``, instead of the threshold
below.
The bounds take the braking-consistent closure whichever barrier the margins have: a fixed rate
``gamma g / dt`` asks a platform that moves fast far from a bound to brake harder than its
motors can (on the step-target workload of ``benchmarks/bench_rrc_models.py`` with a 0.12 rad
tilt bound and relaxed rows sent at the box's best, 5/s made the rows conflict with the foot
polygons and fall back on 290 of 900 ticks with a barrier on the plain angle and 483 on the
smoothed one; the braking-consistent closure on none). Outside a bound (``g < 0``) the row makes
the excess grow by ``gamma |g|`` per tick.

The height is linear in the position, but the angles are not linear in the twist (the platform
normal turns as ``exp(dt [omega]x) w``) and the pose itself is not linear in the motor step. After
the solve every command is therefore checked at the pose it reaches (:func:`first_order`,
:func:`newton`, :func:`shortfalls`): the
first-order pose ``exp(dt [omega]x) R``, ``p + dt v`` of the twist ``M dq / dt``, Newton-corrected
by one inverse-kinematics step (:func:`planner.control.margin_guard.predict_pose`,
:func:`~planner.control.margin_guard.corrected_margins`' step: ``O(|dq|^4)``) where some bound's
predicted excess is within the row's ``near`` distance (1 mm, 0.01 rad) of the bound. The
command is accepted when every predicted excess keeps

.. math::  \\hat g \\ge g - \\min(2 \\max(c, 0), g)

(at most twice the allowed closure and never beyond the bound; outside it, no decrease).
A command short by ``sigma`` on some row gets the secant correction of the margin guard (the
row's bound raised to ``a^T M x + sigma / dt + delta``) and a re-solve, at most
:data:`MAX_CORRECTIONS` times; a command still short is rejected and the tick falls back.

With the controller's motor-lag model (``motor_lag = tau > 0``) the bounds are held, like the
margins, at the rest position ``X = q + tau v`` (where the motors stop if the command is zero from
then on, which the command moves exactly by ``dt u``): the rows are evaluated at the first-order
pose of ``X``, ``x (+) M tau v``, and a command is judged by its predicted pose at ``X + dt u``.

Guarantee: a tick reported ``"solved"`` or ``"relaxed"`` has a predicted excess ``>= 0`` on every
bound that held at its start and whose row was not relaxed (and no decrease on one that did not
hold); a relaxed row (named in :attr:`~planner.control.report.StepReport.relaxed`: the box cannot
brake the approach in time, e.g. after a disturbance) promises only what the box reaches. The
prediction is that of the
motor positions the command reaches (exact to ``O(|dq|^4)`` near a bound; for a lower-mobility
robot the forward kinematics of those positions), under the assumptions of
:mod:`planner.control.margin_guard` (motors as modelled, exact readings).

The work of one controller lives in one float array ``bw`` (:class:`BoundRows`), whose views
:func:`_views` names; the rows themselves are the last rows of the twist block of the QP
(:class:`planner.control.assembly.RowPlan`), assembled there with zero coefficients and no
bounds by :func:`planner.control._kernel.tick` and written here after it.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from screwkin._compiled.so3 import exp_left
from screwkin.errors import ScrewkinError
from screwkin.manipulators.base import LowerMobility
from screwkin.pose import Pose

from ..limits.base import Violation
from ..limits.pose_rows import HEIGHT, SMOOTHING, TABLE_COLUMNS
from ._kernel import _twist_map, barrier_closure, raise_row
from .kinematics import KinematicsReader, packed_state
from .layout import F, H, Q, S, fseg, kin_views, qseg
from .margin_guard import CORRECTION_CUSHION, newton_pose, predict_pose

__all__ = ["MAX_CORRECTIONS", "O_CORRECTIONS", "BoundRows", "has_rows", "pose_excess"]

#: Re-solves per tick after a bound's prediction falls short.
MAX_CORRECTIONS = 3
#: Fraction of the margin barriers' braking fraction (``ControllerGains.barrier_braking``) a
#: bound row plans to brake with: several bounds (a height and a tilt) may need the same axes to
#: brake at once. Measured on the step-target workload of ``benchmarks/bench_rrc_models.py
#: --bounds`` (4 episodes of 900 ticks per robot, seed 0): fallbacks Tsai-Tahmasebi / 3-RPS /
#: Gough-Stewart 26 / 0 / 1 at 1, 1 / 8 / 1 at 0.5; a share that falls as more rows brake at once
#: was worse (81 / 37 / 36: the allowed closure then drops when a second row engages).
BRAKING_SHARE = 0.5
#: Where in the box's range ``[r_min, r_max]`` of a row a relaxed row's lower bound goes: most
#: of the way to the box's best, not all of it (a box vertex is outside the foot polygons, with
#: which a row at the box's best conflicts, so the tick fell back, braked and stayed relaxed).
RELAXED_REACH = 0.75

_NCOL = len(TABLE_COLUMNS)
# header of bw: row start, row count, motors, packed-state size, outputs (the corrections of
# the last check, its largest shortfall)
_B0, _K, _N, _NKIN, O_CORRECTIONS, _O_SHORT = range(6)
_HEAD = 8


def _work_size(k: int, n: int, nkin: int) -> int:
    return _HEAD + k * (_NCOL + 11) + 7 * n + 72 + nkin


@njit(cache=True, error_model="numpy")
def _views(bw):  # pragma: no cover - compiled
    """``(table (k, 9), g, close, coef (k, 6), ghat, short, q_next, R1, p1, lu, M1, kin1, Rx,
    px)``: the bound table, the excess, closure and twist gradient at this tick's reference
    pose, the predicted excess and its shortfall, and the prediction's scratch."""
    k, n, nkin = int(bw[_K]), int(bw[_N]), int(bw[_NKIN])
    o = _HEAD
    table = bw[o : o + k * _NCOL].reshape(k, _NCOL)
    o += k * _NCOL
    g = bw[o : o + k]
    close = bw[o + k : o + 2 * k]
    o += 2 * k
    coef = bw[o : o + 6 * k].reshape(k, 6)
    o += 6 * k
    ghat = bw[o : o + k]
    short = bw[o + k : o + 2 * k]
    o += 2 * k
    q_next = bw[o : o + n]
    R1 = bw[o + n : o + n + 9].reshape(3, 3)
    p1 = bw[o + n + 9 : o + n + 12]
    lu = bw[o + n + 12 : o + n + 60]
    M1 = bw[o + n + 60 : o + 7 * n + 60].reshape(6, n)
    o += 7 * n + 60
    kin1 = bw[o : o + nkin]
    Rx = bw[o + nkin : o + nkin + 9].reshape(3, 3)
    px = bw[o + nkin + 9 : o + nkin + 12]
    return table, g, close, coef, ghat, short, q_next, R1, p1, lu, M1, kin1, Rx, px


@njit(cache=True, error_model="numpy")
def _floor(bw):  # pragma: no cover - compiled
    """Per row the excess a relaxed row promises to first order, ``g + dt l_r`` (``inf`` on a
    row that is not relaxed): the last ``k`` entries of ``bw``."""
    k = int(bw[_K])
    return bw[bw.shape[0] - k :]


@njit(cache=True, error_model="numpy")
def has_rows(bw):  # pragma: no cover - compiled
    """True when the work ``bw`` has bound rows."""
    return bw[_K] > 0


@njit(cache=True, error_model="numpy")
def pose_excess(table, p, R, g, coef):  # pragma: no cover - compiled
    """Per row the excess ``g`` (m, or rad for the smoothed angle of :mod:`planner.limits.
    pose_rows`) at the pose ``(p, R)`` and its gradient per unit twist ``[omega; v_P]`` into
    ``coef``."""
    for i in range(table.shape[0]):
        sign, alpha = table[i, 1], table[i, 2]
        bx, by, bz = table[i, 3], table[i, 4], table[i, 5]
        scale, limit = table[i, 6], table[i, 7]
        rx = R[0, 0] * bx + R[0, 1] * by + R[0, 2] * bz
        ry = R[1, 0] * bx + R[1, 1] * by + R[1, 2] * bz
        rz = R[2, 0] * bx + R[2, 1] * by + R[2, 2] * bz
        h = alpha * p[2] + rz
        if table[i, 0] == HEIGHT:
            g[i] = sign * (h - limit)
            f = sign
        else:
            c = min(max(h / scale, -1.0), 1.0)
            theta, sin = math.acos(c), math.sqrt(max(1.0 - c * c, 0.0))
            eps = SMOOTHING * limit
            phi = math.sqrt(theta * theta + eps * eps)
            g[i] = math.sqrt(limit * limit + eps * eps) - phi
            # d phi / dt = (theta / phi) theta_dot, theta_dot = -h_dot / (scale sin theta)
            f = (theta / sin if sin > 1e-12 else 1.0) / (phi * scale)
        coef[i, 0] = f * ry
        coef[i, 1] = -f * rx
        coef[i, 2] = 0.0
        coef[i, 3] = 0.0
        coef[i, 4] = 0.0
        coef[i, 5] = f * alpha


@njit(cache=True, error_model="numpy")
def assemble(Rm, pm, fb, qd, ci, flags, bw):  # pragma: no cover - compiled
    """This tick's bound rows, after :func:`planner.control._kernel.tick` (which left them
    zero and unbounded): ``A_r = a_r^T M``, the true lower bound ``-c_r / dt`` and the one sent
    (backed off, or relaxed to the best the box reaches, marked in ``flags``). With a lag model
    the reference pose is the first-order pose of the rest position. Returns the number of
    relaxed rows."""
    k = int(bw[_K])
    if k == 0:
        return 0
    n, r0 = ci[H.N], int(bw[_B0])
    table, g, close, coef, _, _, _, _, _, _, _, _, Rx, px = _views(bw)
    sc = fseg(fb, ci, F.SCALARS)
    dt, gamma, backoff, lag = sc[S.DT], sc[S.GAMMA], sc[S.BACKOFF], sc[S.LAG]
    cap, kappa = sc[S.CLOSURE_CAP], sc[S.BARRIER_BRAKE] * BRAKING_SHARE
    floor = _floor(bw)
    M = fseg(fb, ci, F.M).reshape(6, n)
    if lag > 0:
        v = fseg(fb, ci, F.V_EST)
        tw = np.zeros(6)
        for i in range(6):
            s = 0.0
            for j in range(n):
                s += M[i, j] * lag * v[j]
            tw[i] = s
        exp_left(tw[:3], Rm, Rx)
        for i in range(3):
            px[i] = pm[i] + tw[3 + i]
        pose_excess(table, px, Rx, g, coef)
    else:
        pose_excess(table, pm, Rm, g, coef)
    brake = fseg(fb, ci, F.BRAKE)
    A = qseg(qd, ci, Q.A).reshape(ci[H.M], n)
    lb, ub = qseg(qd, ci, Q.LB), qseg(qd, ci, Q.UB)
    l, u = qseg(qd, ci, Q.L), qseg(qd, ci, Q.U)
    true_l, true_u = fseg(fb, ci, F.TRUE_L), fseg(fb, ci, F.TRUE_U)
    count = 0
    for i in range(k):
        r = r0 + i
        a_mu, rmin, rmax, norm1 = 0.0, 0.0, 0.0, 0.0
        for j in range(n):
            s = 0.0
            for m in range(6):
                s += coef[i, m] * M[m, j]
            A[r, j] = s
            rmin += min(s * lb[j], s * ub[j])
            rmax += max(s * lb[j], s * ub[j])
            norm1 += abs(s)
            if ub[j] - lb[j] > 1.5 * brake[j] * dt:
                a_mu += abs(s) * brake[j]
        a_mu *= kappa
        d = g[i]
        if d < 0.0:
            c = gamma * d
        elif a_mu > 0.0:
            c = max(barrier_closure(d, a_mu, dt, cap), gamma * d)
        else:
            c = cap * d
        close[i] = c
        tl = -c / dt
        bl = backoff * (1.0 + norm1 + abs(tl))
        relaxed = tl + 2.0 * bl > rmax
        floor[i] = np.inf
        if relaxed:
            tl = rmin + RELAXED_REACH * (rmax - rmin)
            floor[i] = d + dt * tl
            count += 1
        flags[n + r] = relaxed
        true_l[r], true_u[r] = tl, np.inf
        l[r], u[r] = tl + bl, np.inf
    return count


@njit(cache=True, error_model="numpy")
def first_order(x, q, Rm, pm, fb, ci, bw):  # pragma: no cover - compiled
    """The first-order pose the command ``x`` reaches (at the rest position after it with a
    lag model; :func:`~planner.control.margin_guard.predict_pose`) and the excess there into
    ``ghat``; True when some row's predicted excess is within its ``near`` distance of the bound
    (the prediction then wants the Newton correction of :func:`newton`: far from the bound the
    first-order pose's error, second order in the step, cannot take the excess below it)."""
    table, _, _, coef, ghat, _, q_next, R1, p1, _, _, _, _, _ = _views(bw)
    rest = fseg(fb, ci, F.SCALARS)[S.LAG] > 0
    predict_pose(x, q, Rm, pm, fb, ci, rest, q_next, R1, p1)
    pose_excess(table, p1, R1, ghat, coef)
    near = False
    for i in range(table.shape[0]):
        near = near or ghat[i] < table[i, 8]
    return near


@njit(cache=True, error_model="numpy")
def newton(kin1, bw):  # pragma: no cover - compiled
    """One Newton step of the inverse kinematics from the first-order pose, whose packed state
    is ``kin1``: the pose moves by ``M_1 (q_next - q_1)`` and ``ghat`` is re-evaluated there.
    False when ``J_x`` is singular there."""
    n = int(bw[_N])
    table, _, _, coef, ghat, _, q_next, R1, p1, lu, M1, _, _, _ = _views(bw)
    Jx, Jq, _, _ = kin_views(kin1, n, (kin1.shape[0] - 7 * n - 36) // 7)
    if not _twist_map(Jx, Jq, lu, M1):
        return False
    newton_pose(kin1, q_next, M1, n, R1, p1)
    pose_excess(table, p1, R1, ghat, coef)
    return True


@njit(cache=True, error_model="numpy")
def _threshold(g, c, floor):  # pragma: no cover - compiled
    """The least predicted excess a command may leave (module docstring; ``floor`` what a
    relaxed row promises, else ``inf``)."""
    if g < 0.0:
        return min(g, floor)
    return min(g - min(2.0 * max(c, 0.0), g), floor)


@njit(cache=True, error_model="numpy")
def shortfalls(bw):  # pragma: no cover - compiled
    """Per row the shortfall of ``ghat`` under its threshold into ``short``; the largest."""
    _, g, close, _, ghat, short, _, _, _, _, _, _, _, _ = _views(bw)
    floor = _floor(bw)
    worst = -np.inf
    for i in range(g.shape[0]):
        short[i] = _threshold(g[i], close[i], floor[i]) - ghat[i]
        worst = max(worst, short[i])
    bw[_O_SHORT] = worst
    return worst


@njit(cache=True, error_model="numpy")
def predict_fused(kernel, geometry, x, q, Rm, pm, fb, ci, bw):  # pragma: no cover
    """:func:`first_order`, the Newton correction near a bound with the packed state of the
    compiled ``kernel`` (:func:`~planner.control.kinematics.packed_state`), then
    :func:`shortfalls`; ``inf`` when the predicted pose cannot be evaluated."""
    if first_order(x, q, Rm, pm, fb, ci, bw):
        _, _, _, _, _, short, _, R1, p1, _, _, kin1, _, _ = _views(bw)
        if not (packed_state(kernel, p1, R1, geometry, kin1) and newton(kin1, bw)):
            short[:] = np.inf
            bw[_O_SHORT] = np.inf
            return np.inf
    return shortfalls(bw)


@njit(cache=True, error_model="numpy")
def raise_rows(x, fb, qd, ci, bw, cushion):  # pragma: no cover - compiled
    """Secant correction: every row short by ``sigma > 0`` gets the true lower bound
    ``A_r . x + sigma / dt + cushion`` (and its back-off); False when some corrected bound is
    out of reach of the box."""
    r0 = int(bw[_B0])
    short = _views(bw)[5]
    dt = fseg(fb, ci, F.SCALARS)[S.DT]
    for i in range(short.shape[0]):
        if short[i] > 0.0 and not raise_row(r0 + i, x, short[i] / dt, cushion, fb, qd, ci):
            return False
    return True


class BoundRows:
    """The bound rows of one controller (module docstring): their table, work and checks.

    Parameters
    ----------
    table
        The bound table ``(k, 9)`` (:data:`planner.limits.pose_rows.TABLE_COLUMNS`).
    labels
        One label per row.
    start
        The first bound row among the QP's general rows.
    kinematics
        The controller's :class:`~planner.control.kinematics.KinematicsReader`.

    Attributes
    ----------
    bw
        The float work (:func:`_views`), an argument of the compiled calls.
    corrections
        Re-solves of the last tick's check.
    """

    def __init__(
        self, table: np.ndarray, labels: tuple[str, ...], start: int, kinematics: KinematicsReader
    ) -> None:
        k, n = len(table), kinematics.n
        nkin = kinematics.layout.size
        self.k, self.labels, self.start = k, labels, start
        self.bw = np.zeros(_work_size(k, n, nkin))
        self.bw[[_B0, _K, _N, _NKIN]] = start, k, n, nkin
        self._views = _views(self.bw)
        self._views[0][:] = table
        self._kinematics = kinematics
        model = kinematics.model
        self._lower = isinstance(model, LowerMobility)
        self.max_corrections = MAX_CORRECTIONS
        self.corrections = 0

    def __bool__(self) -> bool:
        return self.k > 0

    @property
    def shortfall(self) -> float:
        """The largest predicted shortfall of the last check (m or rad)."""
        return float(self.bw[_O_SHORT])

    def violations(self, pose: Pose) -> list[Violation]:
        """The bounds ``pose`` breaks (beyond ``1e-12``), as :class:`~planner.limits.
        Violation` records."""
        table = self._views[0]
        g, coef = np.zeros(self.k), np.zeros((self.k, 6))
        pose_excess(table, np.asarray(pose.position), np.asarray(pose.rotation), g, coef)
        out = []
        for lab, e, row in zip(self.labels, g, table, strict=True):
            if not e < -1e-12:
                continue
            if row[0] == HEIGHT:
                text = f"{lab}: the height is {-e:.4g} m beyond its bound at the start pose"
                out.append(Violation(lab, float(-e), text))
                continue
            limit = float(row[7])
            phi = math.sqrt(limit * limit * (1 + SMOOTHING**2)) - e
            angle = math.sqrt(max(phi * phi - (SMOOTHING * limit) ** 2, 0.0))
            text = (
                f"{lab} at {math.degrees(angle):.4g} deg, above its {math.degrees(limit):.4g} "
                "deg, at the start pose"
            )
            out.append(Violation(lab, angle / limit - 1, text))
        return out

    def check(
        self, q: np.ndarray, pose: Pose, x: np.ndarray, fb: np.ndarray, ci: np.ndarray
    ) -> float:
        """The largest shortfall of the command ``x``'s predicted excess (:func:`shortfalls`;
        ``<= 0``: accepted, ``inf`` when the prediction fails), on the path that calls the
        model from Python: the Newton step with the model's packed state, or for a
        lower-mobility robot its forward kinematics of the predicted motor positions."""
        if first_order(x, q, pose.rotation, pose.position, fb, ci, self.bw):
            _, _, _, _, ghat, short, q_next, R1, p1, _, _, _, _, _ = self._views
            try:
                if self._lower:
                    guess = Pose(p1.copy(), R1.copy())
                    real = self._kinematics.model.forward_kinematics(q_next.copy(), guess)
                    R1[:], p1[:] = real.rotation, real.position
                    pose_excess(self._views[0], p1, R1, ghat, self._views[3])
                    ok = True
                else:
                    ok = newton(self._kinematics(Pose(p1.copy(), R1.copy())), self.bw)
            except (ScrewkinError, ValueError, FloatingPointError):
                ok = False
            if not ok:
                short[:] = np.inf
                self.bw[_O_SHORT] = np.inf
                return np.inf
        return float(shortfalls(self.bw))

    def warmup(
        self, q: np.ndarray, pose: Pose, x: np.ndarray, fb: np.ndarray, qd: np.ndarray,
        ci: np.ndarray,
    ) -> None:  # fmt: skip
        """Call every kernel a tick's check can reach once at ``(q, pose)`` with the command
        ``x`` (their compilation, or the load from numba's cache, happens here), on copies of
        the buffers and of this work: nothing of the controller changes. The Newton step and
        the correction, which a tick takes only near a bound, are called whatever ``pose``
        is."""
        scratch = BoundRows(self._views[0], self.labels, self.start, self._kinematics)
        fb, qd = fb.copy(), qd.copy()
        scratch.check(q, pose, x, fb, ci)
        _, _, _, _, _, short, _, R1, p1, _, _, _, _, _ = scratch._views
        if not self._lower:
            newton(self._kinematics(Pose(p1.copy(), R1.copy())), scratch.bw)
        short[:] = 0.0
        raise_rows(x, fb, qd, ci, scratch.bw, CORRECTION_CUSHION)
        self.violations(pose)

    def correct(self, x: np.ndarray, fb: np.ndarray, qd: np.ndarray, ci: np.ndarray) -> bool:
        """Raise the short rows for a re-solve (False: out of reach of the box)."""
        if not np.all(np.isfinite(self._views[5])):
            return False
        return bool(raise_rows(x, fb, qd, ci, self.bw, CORRECTION_CUSHION))
