"""The whole controller tick in one compiled call, for a model with a compiled kinematics kernel
and the compiled QP solver.

Private to :mod:`planner.control.rrc`, whose :meth:`~planner.control.rrc.
ResolvedRateController.step` takes this path when the model has a
:func:`~planner.control.kinematics.packed_state` kernel, the solver is
:mod:`planner.control.active_set` and there are no force rows. :func:`fused_step` runs, in
order, what :meth:`~planner.control.rrc.ResolvedRateController.step` does with Python calls
between compiled ones on the other paths, with the same kernels:

1. the packed state at the measured pose (:func:`~planner.control.kinematics.packed_state`);
2. the assembly (:func:`planner.control._kernel.tick`);
3. the start of the margin guard's tick (:meth:`planner.control.margin_guard.MarginGuard.
   begin`): with a lag model the margins at the rest position ``X = q + tau v`` predicted as
   below for the zero command and the barrier rows' gradients there
   (:func:`~planner.control.margin_guard.rest_gradients`), then the hold-back of the last
   accepted prediction's miss and the barrier rows (:func:`~planner.control.margin_guard.
   begin_rows`), then the stop-point rows from the prediction at the braking command's stop
   point (:func:`~planner.control.margin_guard.stop_rows`);
4. the solve (:func:`planner.control.active_set.solve_dense`, warm-started), and on failure,
   with margin barriers, the solve without them (they conflict jointly with the other rows);
5. the margin guard's loop: clip and check, predict the margins at the pose the command reaches
   (at the rest position after it with a lag model; :func:`planner.control.margin_guard.
   predict_pose`, the packed state there, the Newton correction of
   :func:`~planner.control.margin_guard.corrected_margins` and, near a bound after a large
   step, a second one) and, near a stop row's bound, at the command's stop point; accept
   (:func:`~planner.control.margin_guard.shortfalls` against the tick's reference margins and
   hold-back, :func:`~planner.control.margin_guard.stop_shortfalls` against the stop rows'
   goals) or raise the short barrier and stop rows and re-solve;
6. with platform bounds, their rows after the assembly (:func:`planner.control.bounds.
   assemble`) and after the margin guard's loop their check at the predicted pose and its
   corrections (:func:`_hold_bounds`, :mod:`planner.control.bounds`);
7. the final check and commit (:func:`planner.control._kernel.finish`) and the guard's
   acceptance (:meth:`~planner.control.margin_guard.MarginGuard.accept`: the curvature of the
   accepted prediction, :func:`~planner.control.margin_guard.store_curvature`, that of its
   stop point, :func:`~planner.control.margin_guard.store_stop_curvature`, and the prediction
   itself, whose miss the next tick holds back).

The guard's state between ticks (the carried curvatures and closures in the float buffer; the
rest margins, the last accepted prediction, the hold-back and the stop seed in the guard's own
arrays,
:attr:`~planner.control.margin_guard.MarginGuard.tick_state`) is the one the Python path
keeps, in the same arrays, so the guard's fallback after a fused tick and a Python tick after
one (the measured pose not evaluated here) see what the other path would have left.

It returns a code: the number of relaxed constraints (``>= 0``, the tick is done), or one of
the negative codes below, on which the caller builds the fallback exactly as the other path
does (the reason's numbers are in the output arrays). A failed evaluation of the measured pose
(:data:`KIN_FAILED`) is returned before anything is written, so the caller can run the other
path for that tick (it names the error).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from . import _kernel as _k
from . import bounds as _b
from .active_set import SOLVED, STATUS_TEXT, ActiveSetWorkspace, solve_dense, workspace_size
from .backends import ActiveSetBackend
from .kinematics import KinematicsReader, packed_state
from .layout import F, H, I, Q, S, fseg, iseg, qseg
from .margin_guard import (
    CORRECTION_CUSHION,
    NEAR_BOUND,
    NEWTON_STEP,
    MarginGuard,
    begin_rows,
    corrected_margins,
    near_bound,
    newton_pose,
    predict_pose,
    predict_stop_pose,
    raise_barriers,
    rest_gradients,
    shortfalls,
    store_curvature,
    tick_state_size,
    tick_views,
)
from .stop_point import (
    STOP_EVALS,
    STOP_FAIL_STEP,
    STOP_NEAR,
    STOP_NEWTON_STEP,
    STOP_SIGMAS,
    braking_of,
    keep_stop_seed,
    raise_stop_rows,
    stop_far,
    stop_linear_min,
    stop_rows,
    stop_rows_off,
    stop_seed,
    stop_shortfalls,
    stop_toward_braking,
    store_stop_curvature,
)

__all__ = [
    "FALLBACK_BOUND",
    "FALLBACK_BOUND_SOLVE",
    "FALLBACK_CORRECTION_SOLVE",
    "FALLBACK_MARGIN",
    "FALLBACK_SOLVER",
    "FALLBACK_VIOLATED",
    "KIN_FAILED",
    "FusedTick",
    "fused_step",
]

#: The measured pose could not be evaluated (nothing written).
KIN_FAILED = -10
#: The solver failed; fall back.
FALLBACK_SOLVER = -11
#: A prediction stayed short after the corrections.
FALLBACK_MARGIN = -12
#: The solver failed on a margin correction.
FALLBACK_CORRECTION_SOLVE = -13
#: The answer broke a true bound.
FALLBACK_VIOLATED = -14
#: A platform bound's prediction stayed short after the corrections.
FALLBACK_BOUND = -15
#: The solver failed on a platform-bound correction.
FALLBACK_BOUND_SOLVE = -16
#: A margin's prediction fell short after a platform-bound correction.
FALLBACK_BOUND_MARGIN = -17

# Float work ``fw``: parameters, outputs, then segments whose starts are in the int work ``iw``.
_P_TOL, _P_ITER, _P_NEAR, _P_NEWTON, _P_CUSHION, _P_MAXCORR, _P_GUARD, _P_KERNEL = range(8)
_P_REST, _P_GAIN = 8, 9
_O_SHORTFALL, _O_VIOLATION = 10, 11
_F_HEAD = 12
# Int work ``iw``: segment starts in ``fw``, the outputs, then the solver's working set.
_S_SOLVER, _S_GUARD, _S_SHORT, _S_GEOM, _S_KIN, _S_END = range(6)
_O_ITERATIONS, _O_STATUS, _O_CORRECTIONS = 6, 7, 8
_I_HEAD = 9


def _guard_work_size(n: int, nb: int, size: int) -> int:
    """Floats of the guard's segment of the work for ``n`` motors, ``nb`` margins and a packed
    state of ``size`` (:func:`_guard_views`)."""
    return 9 * n + 60 + 2 * nb + size


@njit(cache=True, error_model="numpy")
def _guard_views(gw, n, nb, nkin):  # pragma: no cover - compiled
    """The guard's scratch in its work segment ``gw``: the predicted motor position ``q_next``
    (n), pose ``R1`` (3 x 3), ``p1`` (3), LU work (48), twist map ``M1`` (6 x n), predicted
    margins ``pred`` (nb), a zero command (n) and the packed state ``kin1`` (``nkin``) there."""
    q_next = gw[:n]
    R1 = gw[n : n + 9].reshape(3, 3)
    p1 = gw[n + 9 : n + 12]
    lu = gw[n + 12 : n + 60]
    M1 = gw[n + 60 : 7 * n + 60].reshape(6, n)
    pred = gw[7 * n + 60 : 7 * n + 60 + nb]
    zero = gw[7 * n + 60 + nb : 8 * n + 60 + nb]
    kin1 = gw[8 * n + 60 + nb : 8 * n + 60 + nb + nkin]
    return q_next, R1, p1, lu, M1, pred, zero, kin1


@njit(cache=True, error_model="numpy")
def _stop_views(gw, n, nb, nkin):  # pragma: no cover - compiled
    """The stop rows' scratch after :func:`_guard_views`: the predicted stop-point margins
    (nb) and the braking command (n)."""
    o = 8 * n + 60 + nb + nkin
    return gw[o : o + nb], gw[o + nb : o + nb + n]


@njit(cache=True, error_model="numpy")
def _predict_stop(kernel, g, x, q, Rm, pm, fb, ci, sigma, gw, nkin, seed):  # pragma: no cover
    """The guard's stop-point prediction (:meth:`planner.control.margin_guard.MarginGuard.
    predicted_stop_margins`) into the stop margins of :func:`_stop_views`; False when a pose
    cannot be evaluated or the Newton steps do not converge."""
    n, nb = ci[H.N], ci[H.NB]
    q_next, R1, p1, lu, M1, _, _, kin1 = _guard_views(gw, n, nb, nkin)
    pred_stop = _stop_views(gw, n, nb, nkin)[0]
    predict_stop_pose(x, q, Rm, pm, fb, ci, sigma, q_next, R1, p1)
    stop_seed(q, q_next, seed, R1, p1)
    size = -1.0
    for step in range(STOP_EVALS):
        if step:
            newton_pose(kin1, q_next, M1, n, R1, p1)
        if not packed_state(kernel, p1, R1, g, kin1):
            return False
        size = corrected_margins(kin1, q_next, n, nb, lu, M1, pred_stop)
        if size < 0:
            return False
        if size <= STOP_NEWTON_STEP:
            break
    if size > STOP_FAIL_STEP:
        return False
    keep_stop_seed(kin1, M1, R1, p1, n, seed)
    return True


@njit(cache=True, error_model="numpy")
def _predict(kernel, g, x, q, Rm, pm, fb, ci, rest, gw, nkin, near, newton):  # pragma: no cover
    """The guard's prediction (:meth:`planner.control.margin_guard.MarginGuard.
    predicted_margins`, ``rest`` its lag model's rest position) into ``pred`` of
    :func:`_guard_views`; False when the predicted pose cannot be evaluated."""
    n, nb = ci[H.N], ci[H.NB]
    q_next, R1, p1, lu, M1, pred, _, kin1 = _guard_views(gw, n, nb, nkin)
    predict_pose(x, q, Rm, pm, fb, ci, rest, q_next, R1, p1)
    for step in range(2):
        if not packed_state(kernel, p1, R1, g, kin1):
            return False
        size = corrected_margins(kin1, q_next, n, nb, lu, M1, pred)
        if size < 0:
            return False
        if step or size <= newton or not near_bound(pred, fb, ci, near):
            break
        newton_pose(kin1, q_next, M1, n, R1, p1)
    return True


@njit(cache=True, error_model="numpy")
def _begin(
    kernel, g, q, Rm, pm, fb, qd, ci, rest, gain, gw, nkin, near, newton, state
):  # pragma: no cover - compiled
    """:meth:`planner.control.margin_guard.MarginGuard.begin` on the guard's arrays ``state =
    (rest margins, last accepted prediction, hold-back, stop seed)``: with a lag model
    (``rest``) the margins at the rest position (the measured ones if they cannot be predicted)
    and, when predicted, the barrier rows' gradients there; then :func:`~planner.control.
    margin_guard.begin_rows`, the last prediction forgotten, and the stop-point rows at the
    braking command's stop point (or the farthest fraction of the way to it that can be
    predicted; off when none can, :func:`~planner.control.margin_guard.stop_rows`)."""
    n, nb = ci[H.N], ci[H.NB]
    rest_m, prev, hold, seed = state
    _, _, _, _, M1, pred, zero, kin1 = _guard_views(gw, n, nb, nkin)
    at_rest = False
    if rest:
        ok = _predict(kernel, g, zero, q, Rm, pm, fb, ci, True, gw, nkin, near, newton)
        rest_m[:] = fseg(fb, ci, F.MARGINS)
        if ok:
            rest_m[:] = pred
            rest_gradients(kin1, M1, n, nb, qd, ci)
            at_rest = True
    ref = rest_m if rest else fseg(fb, ci, F.MARGINS)
    begin_rows(ref, prev, gain, at_rest, hold, fb, qd, ci)
    prev[:] = np.nan
    if ci[H.M] > ci[H.STOP0]:
        pred_stop, b = _stop_views(gw, n, nb, nkin)
        braking_of(fb, ci, b)
        if stop_far(q, b, fb, ci):
            stop_rows_off(fb, qd, ci, False)
            return
        for sigma in STOP_SIGMAS:
            if _predict_stop(kernel, g, b, q, Rm, pm, fb, ci, sigma, gw, nkin, seed):
                stop_rows(kin1, M1, pred_stop, b, sigma, fb, qd, ci)
                return
        stop_rows_off(fb, qd, ci, True)


@njit(cache=True, error_model="numpy")
def _solve(qd, ci, x, wsf, ws_k, ws_s, primal_tol, iter_limit):  # pragma: no cover
    """:func:`~planner.control.active_set.solve_dense` on the QP data ``qd``."""
    n, m = ci[H.N], ci[H.M]
    return solve_dense(
        qseg(qd, ci, Q.P).reshape(n, n),
        qseg(qd, ci, Q.QV),
        qseg(qd, ci, Q.LB),
        qseg(qd, ci, Q.UB),
        qseg(qd, ci, Q.A).reshape(m, n),
        qseg(qd, ci, Q.L),
        qseg(qd, ci, Q.U),
        x,
        wsf,
        ws_k,
        ws_s,
        primal_tol,
        iter_limit,
    )


@njit(cache=True, error_model="numpy")
def _drop_barriers(fb, qd, ci, flags):  # pragma: no cover - compiled
    """The barrier rows and their stop-point rows sent without a lower bound and marked
    relaxed (what the controller's ``_drop_barriers`` does); returns how many."""
    n = ci[H.N]
    src = iseg(ci, I.TWIST_SRC)
    l, true_l = qseg(qd, ci, Q.L), fseg(fb, ci, F.TRUE_L)
    count = 0
    for r in range(ci[H.NT]):
        if src[r] >= 0:
            l[r] = -np.inf
            true_l[r] = -np.inf
            flags[n + r] = True
            count += 1
    for r in range(ci[H.STOP0], ci[H.M]):
        l[r] = -np.inf
        true_l[r] = -np.inf
        flags[n + r] = True
        count += 1
    return count


@njit(cache=True, error_model="numpy")
def _hold_bounds(
    kernel, g, x, q, Rm, pm, fb, qd, ci, rest, bw, has_guard, gw, nkin, near, newton, wsf, ws_k,
    ws_s, primal_tol, iter_limit, ref, hold, short, iw, iterations,
):  # fmt: skip  # pragma: no cover - compiled
    """The platform bounds' check of the command ``x`` and its corrections
    (:mod:`planner.control.bounds`; what the controller's ``_hold_bounds`` does): returns 0,
    or the fallback code. After a re-solve the margins are checked again (the guard's
    prediction of the new command, which its acceptance then stores)."""
    tol = fseg(fb, ci, F.SCALARS)[S.TOLERANCE]
    corrections = 0
    bw[_b.O_CORRECTIONS] = 0.0
    while True:
        viol = _k._clip_check(x, fb, qd, ci)
        if not viol <= tol:
            return 0  # the final check rejects it
        worst = _b.predict_fused(kernel, g, x, q, Rm, pm, fb, ci, bw)
        if worst <= 0.0:
            return 0
        if corrections >= _b.MAX_CORRECTIONS or not _b.raise_rows(
            x, fb, qd, ci, bw, CORRECTION_CUSHION
        ):
            return FALLBACK_BOUND
        corrections += 1
        bw[_b.O_CORRECTIONS] = corrections
        status, its = _solve(qd, ci, x, wsf, ws_k, ws_s, primal_tol, iter_limit)
        iterations += max(its, 0)
        iw[_O_ITERATIONS], iw[_O_STATUS] = iterations, status
        if status != SOLVED:
            return FALLBACK_BOUND_SOLVE
        if has_guard:
            viol = _k._clip_check(x, fb, qd, ci)
            if viol <= tol:
                pred = _guard_views(gw, ci[H.N], ci[H.NB], nkin)[5]
                if _predict(kernel, g, x, q, Rm, pm, fb, ci, rest, gw, nkin, near, newton):
                    worst = shortfalls(pred, ref, hold, fb, ci, short)
                else:
                    worst = np.inf
                if worst > 0.0:
                    return FALLBACK_BOUND_MARGIN


@njit(cache=True, error_model="numpy")
def fused_step(Rm, pm, Rt, pt, q, ff, fb, qd, ci, flags, fw, iw, tick, bw):  # pragma: no cover
    """One tick (module docstring) on the work ``fw``, ``iw`` of :class:`FusedTick`, the
    margin guard's state between ticks ``tick`` (:attr:`FusedTick.state`) and the platform
    bounds' work ``bw`` (:class:`planner.control.bounds.BoundRows`); returns the relaxed count
    or a negative code. The command is left in the solver's ``x``."""
    n, nb = ci[H.N], ci[H.NB]
    state = tick_views(tick, n, nb, ci[H.NT])
    primal_tol, iter_limit = fw[_P_TOL], int(fw[_P_ITER])
    near, newton, cushion = fw[_P_NEAR], fw[_P_NEWTON], fw[_P_CUSHION]
    max_corr, has_guard, kernel = int(fw[_P_MAXCORR]), fw[_P_GUARD] > 0.5, int(fw[_P_KERNEL])
    rest, gain = fw[_P_REST] > 0.5, fw[_P_GAIN]
    solver = fw[iw[_S_SOLVER] : iw[_S_GUARD]]
    x, wsf = solver[:n], solver[n:]
    ws_k, ws_s = iw[_I_HEAD : _I_HEAD + n + 1], iw[_I_HEAD + n + 1 : _I_HEAD + 2 * n + 2]
    gw = fw[iw[_S_GUARD] : iw[_S_SHORT]]
    nt = ci[H.NT]
    short = fw[iw[_S_SHORT] : iw[_S_SHORT] + nt]
    short_stop = fw[iw[_S_SHORT] + nt : iw[_S_GEOM]]
    has_stop = ci[H.M] > ci[H.STOP0]
    g = fw[iw[_S_GEOM] : iw[_S_KIN]]
    kin = fw[iw[_S_KIN] : iw[_S_END]]
    nkin = kin.shape[0]
    pred = _guard_views(gw, n, nb, nkin)[5]
    pred_stop, b = _stop_views(gw, n, nb, nkin)
    rest_m, prev, hold, seed = state
    stop_predicted = False
    ref = rest_m if rest else fseg(fb, ci, F.MARGINS)
    iw[_O_ITERATIONS], iw[_O_STATUS], iw[_O_CORRECTIONS] = -1, SOLVED, 0
    fw[_O_SHORTFALL], fw[_O_VIOLATION] = 0.0, 0.0
    if not packed_state(kernel, pm, Rm, g, kin):
        return KIN_FAILED
    code = _k.tick(Rm, pm, Rt, pt, q, ff, kin, True, fb, qd, ci, flags)
    if code < 0:
        return code
    code += _b.assemble(Rm, pm, fb, qd, ci, flags, bw)
    if has_guard:
        _begin(kernel, g, q, Rm, pm, fb, qd, ci, rest, gain, gw, nkin, near, newton, state)
    status, its = _solve(qd, ci, x, wsf, ws_k, ws_s, primal_tol, iter_limit)
    iterations = its
    if status != SOLVED and has_guard:
        # the barrier rows conflict jointly with the other rows: the guard alone decides
        code += _drop_barriers(fb, qd, ci, flags)
        status, its = _solve(qd, ci, x, wsf, ws_k, ws_s, primal_tol, iter_limit)
        iterations += max(its, 0)
    iw[_O_ITERATIONS], iw[_O_STATUS] = iterations, status
    if status != SOLVED:
        return FALLBACK_SOLVER
    tol = fseg(fb, ci, F.SCALARS)[S.TOLERANCE]
    sc_dt = fseg(fb, ci, F.SCALARS)[S.DT]
    if has_guard:
        corrections = 0
        while True:
            viol = _k._clip_check(x, fb, qd, ci)
            if not viol <= tol:
                break
            stop_predicted = False
            short_stop[:] = 0.0
            if _predict(kernel, g, x, q, Rm, pm, fb, ci, rest, gw, nkin, near, newton):
                worst = shortfalls(pred, ref, hold, fb, ci, short)
                if has_stop and stop_linear_min(x, fb, qd, ci) < STOP_NEAR:
                    if _predict_stop(kernel, g, x, q, Rm, pm, fb, ci, 1.0, gw, nkin, seed):
                        stop_predicted = True
                        worst = max(worst, stop_shortfalls(pred_stop, fb, ci, short_stop))
                    elif stop_toward_braking(x, b, fb, qd, ci, short_stop):
                        worst = max(worst, np.max(short_stop))
                    else:
                        short_stop[:] = np.inf
                        worst = np.inf
            else:
                short[:] = np.inf
                worst = np.inf
            if worst <= 0.0:
                break
            fw[_O_SHORTFALL] = worst
            if (
                corrections >= max_corr
                or not np.all(np.isfinite(short))
                or not np.all(np.isfinite(short_stop))
            ):
                return FALLBACK_MARGIN
            if not raise_barriers(x, short, fb, qd, ci, cushion):
                return FALLBACK_MARGIN
            if not raise_stop_rows(x, short_stop, fb, qd, ci, cushion * sc_dt):
                return FALLBACK_MARGIN
            corrections += 1
            iw[_O_CORRECTIONS] = corrections
            status, its = _solve(qd, ci, x, wsf, ws_k, ws_s, primal_tol, iter_limit)
            iterations += max(its, 0)
            iw[_O_ITERATIONS], iw[_O_STATUS] = iterations, status
            if status != SOLVED:
                return FALLBACK_CORRECTION_SOLVE
    if _b.has_rows(bw):
        out = _hold_bounds(kernel, g, x, q, Rm, pm, fb, qd, ci, rest, bw, has_guard, gw, nkin,
                           near, newton, wsf, ws_k, ws_s, primal_tol, iter_limit, ref, hold,
                           short, iw, iterations)  # fmt: skip
        if out < 0:
            return out
    viol = _k.finish(x, fb, qd, ci)
    if not viol <= tol:
        fw[_O_VIOLATION] = viol
        return FALLBACK_VIOLATED
    if has_guard:
        # the accepted command's second-order change and prediction, for the next tick
        store_curvature(x, pred, ref, fb, qd, ci)
        store_stop_curvature(x, pred_stop, stop_predicted, fb, qd, ci)
        prev[:] = pred
    return code


class FusedTick:
    """The work of :func:`fused_step` for one controller, and its outputs.

    Parameters
    ----------
    kinematics
        The controller's reader; its kernel (:func:`~planner.control.kinematics.kernel_of`)
        must not be ``KERNEL_NONE``.
    backend
        The controller's :class:`~planner.control.backends.ActiveSetBackend`: its workspace
        is moved into this work, so its warm start and ``reset`` are the fused tick's.
    ci
        The controller's integer layout.
    guard
        The controller's margin guard, or ``None``: its parameters (read here, once) and the
        arrays it keeps from tick to tick (:attr:`state`), which the fused tick shares with
        it, so a tick of either path (or the guard's fallback) continues the other's.

    Attributes
    ----------
    fw, iw
        Float and int work, the last two arguments of :func:`fused_step`.
    """

    def __init__(
        self,
        kinematics: KinematicsReader,
        backend: ActiveSetBackend,
        ci: np.ndarray,
        guard: MarginGuard | None,
    ) -> None:
        n, nb, m, nt = int(ci[H.N]), int(ci[H.NB]), int(ci[H.M]), int(ci[H.NT])
        size = kinematics.layout.size
        g = np.asarray(kinematics.geometry, dtype=float)
        ns = m - int(ci[H.STOP0])
        lengths = (
            n + workspace_size(n, m), _guard_work_size(n, nb, size), nt + ns, g.size, size
        )  # fmt: skip
        starts = np.concatenate([[_F_HEAD], _F_HEAD + np.cumsum(lengths)]).astype(np.int64)
        self.fw = np.zeros(int(starts[-1]))
        self.iw = np.zeros(_I_HEAD + 2 * (n + 1), dtype=np.int64)
        self.iw[: _S_END + 1] = starts
        self.fw[starts[3] : starts[4]] = g
        self.fw[:_O_SHORTFALL] = (
            backend.primal_tol,
            backend.iter_limit,
            NEAR_BOUND,
            NEWTON_STEP,
            CORRECTION_CUSHION,
            0 if guard is None else guard.max_corrections,
            guard is not None,
            kinematics.kernel,
            guard is not None and guard.rest,
            0.0 if guard is None else guard.miss_gain,
        )
        backend.workspace = ActiveSetWorkspace(
            n, m, self.fw[starts[0] : starts[1]], self.iw[_I_HEAD:]
        )
        self._x = backend.workspace.x
        #: The margin guard's state between ticks, which the tick reads and writes
        #: (:attr:`~planner.control.margin_guard.MarginGuard.tick_buffer`; a placeholder
        #: without a guard), an argument of :func:`fused_step`.
        self.state: np.ndarray
        if guard is None:
            self.state = np.zeros(tick_state_size(n, nb, nt))
            self.state[nb : 2 * nb] = np.nan
            self.state[2 * nb + nt :] = np.nan
        else:
            self.state = guard.tick_buffer

    @property
    def x(self) -> np.ndarray:
        """The command of the last tick (a view of the work)."""
        return self._x

    @property
    def iterations(self) -> int:
        """Solver iterations of the last tick (all its solves)."""
        return int(self.iw.item(_O_ITERATIONS))

    @property
    def status(self) -> str:
        """The last solve's status text."""
        return STATUS_TEXT[int(self.iw.item(_O_STATUS))]

    @property
    def corrections(self) -> int:
        """Margin corrections (re-solves) of the last tick."""
        return int(self.iw.item(_O_CORRECTIONS))

    @property
    def shortfall(self) -> float:
        """The predicted shortfall that made the last tick fall back (margin units)."""
        return float(self.fw.item(_O_SHORTFALL))

    @property
    def violation(self) -> float:
        """How much the last answer broke a true bound, when that made the tick fall back."""
        return float(self.fw.item(_O_VIOLATION))
