"""Refinement of a knot solution until it holds its limits between the knots too.

After each solve the trajectory is sampled at ``options.check_rate`` (1 kHz by default,
:func:`verify`). Where a limit is broken between knots (by the relative excess ``e`` of
:meth:`planner.limits.Limit.excess`, beyond the tolerance) the planner

1. **tightens** that limit's knot rows at the two knots of every broken interval (the factor
   ``s`` of :mod:`planner.limits.nlp_rows` divided by ``1 + e + tolerance``, each limit by its own
   rule: rate limits and path limits -- height, tilt, cone, foot regions, reach, margins --
   alike) and re-solves, warm-started (:func:`tighten`, :func:`bounds`);
2. when the rounds on a grid do not clear the check, **splits** every interval that still breaks a
   limit (:func:`split_grid`) and starts the rounds again on the finer grid;
3. finally **stretches** time uniformly (:func:`stretch_to_rate_limits`) by the least factor
   that removes the rate limits' remaining excess exactly (rates scale by ``k^-r``,
   :attr:`planner.limits.Limit.rate_order`; motor forces by their own rule,
   ``tau = tau_dyn / k^2 + tau_static``, :meth:`planner.limits.force.ForceLimit.stretch`).

:func:`binding` names the rows that bind or are violated at a solution, by the limits' labels.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace
from types import SimpleNamespace
from typing import Any

import numpy as np

from screwkin.errors import ScrewkinError

from ..limits import LimitSet
from ..limits.force import ForceLimit
from ..limits.nlp_rows import KnotRows
from ..trajectory.result import KnotTrajectory
from ..trajectory.verification import LimitCheck, check_trajectory
from .model_rows import ManifoldConstraint, Reach
from .problem import PlanOptions, TrajectoryProblem, rotvec
from .transcription import GridStructure, NLPSolution, Transcription

__all__ = [
    "binding",
    "bounds",
    "regrid",
    "split_grid",
    "stretch_to_rate_limits",
    "tighten",
    "verify",
]

#: Per limit row block (its index in the problem's row list) the tightening factors
#: ``(occurrences, size)``.
Backoff = dict[int, np.ndarray]


def verify(traj: KnotTrajectory, problem: TrajectoryProblem, options: PlanOptions) -> LimitCheck:
    """The between-knot check of ``traj`` against every limit of ``problem``.

    When the robot cannot take a sampled pose (the inverse kinematics raises between knots),
    the check is made of the pose-only model rows (:class:`~planner.trajopt.model_rows.Reach`,
    :class:`~planner.trajopt.model_rows.ManifoldConstraint`), which say where and by how much.
    """
    extra = tuple(i for i in problem.limit_set if isinstance(i, (Reach, ManifoldConstraint)))
    try:
        return check_trajectory(
            traj,
            problem.limits,
            problem.margin,
            problem.bounds,
            options.check_rate,
            options.check_tolerance,
            extra=extra,
            dynamics=problem.limit_set.dynamics,
        )
    except ScrewkinError:
        n = max(int(np.ceil(traj.duration * options.check_rate)) + 1, 2)
        t = np.linspace(0.0, traj.duration, n)
        sample = SimpleNamespace(times=t, poses=traj.pose_at(t))
        cols: dict[str, np.ndarray] = {}
        for item in extra:
            cols.update(item.excess(problem.model, sample))
        if not cols:
            raise
        worst = np.max(np.stack(list(cols.values()), axis=1), axis=1)
        families = {k: float(v.max()) for k, v in cols.items()}
        return LimitCheck(t, worst, families, float(options.check_tolerance), cols, None)


def bounds(
    tr: Transcription,
    problem: TrajectoryProblem,
    options: PlanOptions,
    specs: list[KnotRows],
    backoff: Mapping[int, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(lbx, ubx, lbg, ubg)`` of the NLP: fixed poses, the start's twist (and twist rate when
    fixed), rest at the goal (and zero twist rate with smooth ends) as variable bounds, the
    limits' rows from their specifications ``specs`` tightened by ``backoff``."""
    st = tr.structure
    N = st.n_knots
    lbx = np.full(tr.n_x, -np.inf)
    ubx = np.full(tr.n_x, np.inf)
    for k in range(N):
        r = tr.state_index(k, slice(3, 6))
        lbx[r], ubx[r] = -0.99 * np.pi, 0.99 * np.pi
    for j, k in enumerate(st.phase_knots):
        pose = problem.poses[j]
        ip, ir = tr.state_index(k, slice(0, 3)), tr.state_index(k, slice(3, 6))
        lbx[ip] = ubx[ip] = pose.position
        lbx[ir] = ubx[ir] = rotvec(problem, pose)
    for k, xi in ((0, problem.start_twist), (N - 1, np.zeros(6))):
        ixi = tr.state_index(k, slice(6, 12))
        lbx[ixi] = ubx[ixi] = xi
    end_rates = (
        (0, problem.fixed_start_rate),
        (N - 1, np.zeros(6) if problem.smooth_ends else None),
    )
    for k, rate in end_rates:
        if rate is not None:
            ia = tr.state_index(k, slice(12, 18))
            lbx[ia] = ubx[ia] = rate
    it = tr.time_index
    lbx[it], ubx[it] = 1e-3, options.max_duration
    im = tr.margin_index
    mg = np.array([problem.margin.inverse, problem.margin.forward])
    lbx[im] = mg
    ubx[im] = 1.0 if problem.weights[2] > 0 else mg

    lbg = np.full(tr.n_g, -np.inf)
    ubg = np.full(tr.n_g, np.inf)
    backoff = backoff or {}
    fixed_start = problem.moving_start and problem.fixed_start_rate is not None
    for block in tr.rows.blocks:
        if block.equality:
            if block.name.startswith("dynamics"):
                lbg[block.index] = ubg[block.index] = 0.0
            elif block.name == "duration" and problem.duration is not None:
                lbg[block.index] = ubg[block.index] = problem.duration
            continue
        spec = specs[block.spec]
        s = backoff.get(block.spec)
        lo, hi = spec.bounds(np.ones(block.index.shape) if s is None else s)
        lbg[block.index] = lo
        ubg[block.index] = hi
        if fixed_start and block.where == "every":
            # Rows of the fully fixed first knot are constants, checked before the solve
            # (planner.trajopt.problem.check_start_state, to the check's tolerance).
            first = block.index[block.knots == 0]
            lbg[first], ubg[first] = -np.inf, np.inf
    return lbx, ubx, lbg, ubg


def tighten(backoff: Backoff, check: LimitCheck, traj: KnotTrajectory, tr: Transcription) -> bool:
    """Tighten the knot rows around every interval where the check found an excess.

    The factor of the broken label's rows at the interval's knots (interval rows: the interval
    itself) is divided by ``1 + excess + tolerance``. Returns False when a broken label has no
    knot rows (nothing to tighten: the grid must be split instead).
    """
    kt = traj.knot_times
    N = len(kt)
    tol = check.tolerance
    changed = False
    owners: dict[str, list[tuple[Any, np.ndarray]]] = {}
    for block in tr.rows.limit_blocks():
        for lab in set(block.labels):
            comps = np.array([c for c, x in enumerate(block.labels) if x == lab])
            owners.setdefault(lab, []).append((block, comps))
    for lab, excess in check.excess.items():
        if excess.max() <= tol:
            continue
        if lab not in owners:
            return False
        bad = excess > tol
        k = np.clip(np.searchsorted(kt, check.times[bad], side="right") - 1, 0, N - 2)
        for block, comps in owners[lab]:
            arr = backoff.setdefault(block.spec, np.ones(block.index.shape))
            for kk in np.unique(k):
                e = float(excess[bad][k == kk].max())
                knots = (kk,) if block.where == "interval" else (kk, kk + 1)
                occ = np.flatnonzero(np.isin(block.knots, knots))
                arr[np.ix_(occ, comps)] /= 1 + e + tol
                changed = changed or occ.size > 0
    return changed


def split_grid(
    structure: GridStructure, fractions: np.ndarray, traj: KnotTrajectory, check: LimitCheck
) -> tuple[GridStructure, np.ndarray]:
    """Split every interval that holds a sample breaking a limit; return the new grid."""
    bad_t = check.times[check.worst > check.tolerance]
    kt = traj.knot_times
    bad = set(np.unique(np.clip(np.searchsorted(kt, bad_t, side="right") - 1, 0, len(kt) - 2)))
    new_f: list[float] = []
    phase_knots = [0]
    pk = structure.phase_knots
    for j in range(structure.n_phases):
        for k in range(pk[j], pk[j + 1]):
            if k in bad:
                new_f += [fractions[k] / 2, fractions[k] / 2]
            else:
                new_f.append(fractions[k])
        phase_knots.append(len(new_f))
    new_structure = replace(structure, n_knots=len(new_f) + 1, phase_knots=tuple(phase_knots))
    return new_structure, np.array(new_f)


#: Share of a phase's knots that :func:`regrid` places by the changes of the motor
#: accelerations (the rest stay spread uniformly in time).
SWITCH_SHARE = 0.5


def regrid(
    structure: GridStructure,
    fractions: np.ndarray,
    traj: KnotTrajectory,
    acceleration: np.ndarray,
    share: float | None = None,
) -> np.ndarray:
    """Grid fractions of the same structure with the knots moved to where the motor
    accelerations change (a bang-bang profile's switches).

    The twist rate is linear between knots, so a step of a motor acceleration (a switch of a
    minimum-time profile) takes at least one interval, and costs about a fixed fraction of
    that interval in duration. Per phase, interval ``k`` of ``traj``'s knots gets the mass
    ``(1 - share) h_k / T + share J_k / sum(J)``, ``J_k = max_j |qddot_j(t_{k+1}) -
    qddot_j(t_k)| / a_j``, and the new knots divide the cumulative mass (piecewise linear in
    time) into equal parts, so a ``share`` (default :data:`SWITCH_SHARE`) of the knots
    gathers at the switches. Returns ``fractions`` unchanged where no acceleration changes.
    """
    share = SWITCH_SHARE if share is None else share
    kt = traj.knot_times
    qdd = np.asarray(traj.sample(kt).qddot, dtype=float) / np.asarray(acceleration, dtype=float)
    jump = np.abs(np.diff(qdd, axis=0)).max(axis=1)
    out = np.array(fractions, dtype=float)
    pk = structure.phase_knots
    for j in range(structure.n_phases):
        k0, k1 = pk[j], pk[j + 1]
        t = kt[k0 : k1 + 1]
        h = np.diff(t)
        J = jump[k0:k1]
        if J.sum() <= 0.0:
            continue
        mass = (1.0 - share) * h / h.sum() + share * J / J.sum()
        cum = np.concatenate([[0.0], np.cumsum(mass)])
        cum /= cum[-1]
        new_t = np.interp(np.linspace(0.0, 1.0, k1 - k0 + 1), cum, t)
        out[k0:k1] = np.diff(new_t) / (t[-1] - t[0])
    return out


def _grid_times(structure: GridStructure, fractions: np.ndarray, phase_times: np.ndarray):
    """Knot times of a grid whose phases start and end at ``phase_times``."""
    out = [np.zeros(1) + phase_times[0]]
    pk = structure.phase_knots
    for j in range(structure.n_phases):
        f = np.cumsum(fractions[pk[j] : pk[j + 1]])
        out.append(phase_times[j] + (phase_times[j + 1] - phase_times[j]) * f)
    return np.concatenate(out)


def carry_backoff(
    backoff: Backoff,
    old_tr: Transcription,
    new_tr: Transcription,
    traj: KnotTrajectory,
    new_fractions: np.ndarray,
) -> Backoff:
    """The tightening factors of ``old_tr``'s grid carried onto the finer grid of ``new_tr``.

    A knot of both grids keeps its factor; a knot added inside an old interval takes the
    smaller factor of the interval's ends; an interval row that of the old interval holding
    it. ``traj`` is the trajectory on the old grid (its knot times place the new knots).
    """
    if not backoff:
        return {}
    old_t = traj.knot_times
    phase_t = old_t[list(old_tr.structure.phase_knots)]
    new_t = _grid_times(new_tr.structure, new_fractions, phase_t)
    N_old = len(old_t)
    pos = np.clip(np.searchsorted(old_t, new_t, side="right") - 1, 0, N_old - 2)
    on_knot = np.isclose(new_t, old_t[pos], rtol=0, atol=1e-12 * max(1.0, old_t[-1]))
    new_blocks = {b.spec: b for b in new_tr.rows.limit_blocks()}
    out: Backoff = {}
    for block in old_tr.rows.limit_blocks():
        arr = backoff.get(block.spec)
        nb = new_blocks.get(block.spec)
        if arr is None or nb is None:
            continue
        size = arr.shape[1]
        if block.where == "interval":
            per = np.ones((N_old - 1, size))
            per[block.knots] = arr
            mid = 0.5 * (new_t[nb.knots] + new_t[nb.knots + 1])
            j = np.clip(np.searchsorted(old_t, mid, side="right") - 1, 0, N_old - 2)
            out[block.spec] = per[j]
            continue
        per = np.ones((N_old, size))
        per[block.knots] = arr
        k = pos[nb.knots]
        here = np.where(on_knot[nb.knots, None], per[k], np.minimum(per[k], per[k + 1]))
        out[block.spec] = here
    return out


def _rate_excess_bound(
    series: np.ndarray, times: np.ndarray, knot_times: np.ndarray, at_knots: np.ndarray
) -> float:
    """An upper bound on the excess ``e(t)`` of one limit over the whole trajectory.

    Between knots a Hermite segment is a polynomial, so ``e`` is smooth there and rises at most
    ``max |e''| dt^2 / 8`` above the larger of two neighbouring samples; ``max |e''| dt^2`` is
    taken per segment as its largest second difference of samples inside that segment. At
    a knot the twist rate's slope may jump (a bang-bang motor profile has its corners there),
    so a second difference across a knot measures the corner, not the curvature: the value at
    the knot itself (``at_knots``) bounds that sample interval instead. The bound of a segment
    is its largest value (samples and its two knots) plus its curvature term.
    """
    seg = np.clip(np.searchsorted(knot_times, times, side="right") - 1, 0, len(knot_times) - 2)
    n_seg = len(knot_times) - 1
    d2 = np.abs(np.diff(series, 2))
    inside = seg[:-2] == seg[2:]
    curv = np.zeros(n_seg)
    have = np.zeros(n_seg, dtype=bool)
    np.maximum.at(curv, seg[1:-1][inside], d2[inside])
    have[seg[1:-1][inside]] = True
    if not have.all():
        # A segment with fewer than three samples: the largest curvature of any segment.
        curv[~have] = d2.max(initial=0.0)
    top = np.full(n_seg, -np.inf)
    np.maximum.at(top, seg, series)
    top = np.maximum(top, np.maximum(at_knots[:-1], at_knots[1:]))
    return float(np.max(top + curv / 8))


#: Samples added inside a knot interval that holds fewer than three samples of the check, so
#: that :func:`_rate_excess_bound` measures its own curvature.
SHORT_SEGMENT_SAMPLES = 5


def _with_short_segments(
    traj: KnotTrajectory, check: LimitCheck, limit_set: LimitSet, labels: list[str]
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The check's times and the excess series of ``labels``, with
    :data:`SHORT_SEGMENT_SAMPLES` more samples inside every knot interval shorter than two
    sample spacings (short intervals gather at the acceleration switches,
    :func:`regrid`)."""
    kt = traj.knot_times
    seg = np.clip(np.searchsorted(kt, check.times, side="right") - 1, 0, len(kt) - 2)
    count = np.bincount(seg, minlength=len(kt) - 1)
    short = np.flatnonzero(count < 3)
    if short.size == 0 or not labels:
        return check.times, {lab: check.excess[lab] for lab in labels}
    u = np.arange(1, SHORT_SEGMENT_SAMPLES + 1) / (SHORT_SEGMENT_SAMPLES + 1)
    extra = (kt[short, None] + u[None, :] * (kt[short + 1] - kt[short])[:, None]).reshape(-1)
    more = limit_set.excess(traj.sample(extra))
    times = np.concatenate([check.times, extra])
    order = np.argsort(times, kind="stable")
    series = {lab: np.concatenate([check.excess[lab], more[lab]])[order] for lab in labels}
    return times[order], series


def stretch_to_rate_limits(
    traj: KnotTrajectory, check: LimitCheck, limit_set: LimitSet
) -> tuple[KnotTrajectory, float]:
    """The same path timed ``k`` times slower, with ``k`` the least that clears every rate limit.

    A limit of rate order ``r`` (:meth:`planner.limits.LimitSet.rate_order`) whose relative
    excess can reach ``e`` needs ``k^r >= 1 + e``. ``e`` bounds the excess everywhere
    (:func:`_rate_excess_bound`: per segment between knots the largest sampled or knot value
    plus the chord bound of the segment's own curvature; an interval too short to hold three
    samples of the check is sampled more finely for it), so the limit holds between the
    samples too; corners of the profile at the knots (bang-bang motor accelerations) are
    measured at the knots, not charged as curvature.
    A motor force limit is not homogeneous in time (gravity does not scale): per sample its
    least stretch ``k_s`` is :meth:`planner.limits.force.ForceLimit.stretch`, and ``k_s^2 - 1``
    (the excess the dynamic part alone would have at rate order 2) is bounded between the
    samples the same way. Where gravity alone breaks the limit no stretch helps and none is
    taken for it (the check then reports it).
    The knot times scale by ``k``, twists by ``1/k`` and twist rates by ``1/k^2``; the Hermite
    segments are written in normalised time, so the path is unchanged point for point.
    """
    k = 1.0
    kt = traj.knot_times
    rated = [
        lab
        for lab, series in check.excess.items()
        if limit_set.rate_order(lab) is not None and len(series) >= 3
    ]
    forces = [i for i in limit_set if isinstance(i, ForceLimit)] if len(check.times) >= 3 else []
    if not rated and not forces:
        return traj, 1.0
    times, series = _with_short_segments(traj, check, limit_set, rated)
    knot_excess = limit_set.excess(traj.sample(kt))
    for lab in rated:
        order = limit_set.rate_order(lab)
        assert order is not None
        e = _rate_excess_bound(series[lab], times, kt, knot_excess[lab])
        if e > 0:
            k = max(k, (1.0 + e) ** (1.0 / order))
    for item in forces:
        k = max(k, _force_stretch(item, traj, check.times))
    return stretched(traj, k), k


def stretched(traj: KnotTrajectory, k: float) -> KnotTrajectory:
    """``traj`` timed ``k >= 1`` times slower along the same path: knot times times ``k``,
    twists over ``k``, twist rates over ``k^2`` (the Hermite segments are written in
    normalised time, so the path is unchanged point for point)."""
    if k == 1.0:
        return traj
    rates = None if traj.knot_twist_rates is None else traj.knot_twist_rates / k**2
    return KnotTrajectory(
        traj.model,
        traj.knot_times * k,
        traj.knot_poses,
        traj.knot_twists / k,
        rates,
        evaluator=traj.evaluator,
    )


#: Samples per knot segment at which :func:`stretch_sampled` measures the rate excess.
SEGMENT_SAMPLES = 64


def stretch_sampled(
    traj: KnotTrajectory, limit_set: LimitSet, samples: int = SEGMENT_SAMPLES
) -> tuple[KnotTrajectory, float]:
    """The same path timed ``k`` times slower, with ``k`` the least that clears every rate
    limit (and force limit) on ``samples`` samples of every knot segment:
    ``k^r = 1 + e`` for the largest sampled relative excess ``e`` of a limit of rate order
    ``r``.

    For trajectories whose segments are short against :func:`stretch_to_rate_limits`'s
    chord bound (a TOPP-timed line as knots: two knots about each gridpoint, where the
    Hermite segment between them overshoots the line's rates by ~1e-4 in a spike a uniform
    sampling misses), where that bound is loose by orders of magnitude. Sampled per segment,
    the excess a quintic segment hides between samples ``h`` apart is ``O(h^2)`` of its rates'
    curvature (fewer samples give a lower bound of ``k``)."""
    kt = traj.knot_times
    u = np.linspace(0.0, 1.0, samples + 1)[:-1]
    t = np.concatenate([(kt[:-1, None] + np.diff(kt)[:, None] * u).reshape(-1), kt[-1:]])
    sample = traj.sample(t)
    k = 1.0
    for lab, series in limit_set.excess(sample).items():
        order = limit_set.rate_order(lab)
        e = float(np.max(series))
        if order is not None and e > 0:
            k = max(k, (1.0 + e) ** (1.0 / order))
    for item in (i for i in limit_set if isinstance(i, ForceLimit)):
        k = max(k, _force_stretch(item, traj, t))
    return stretched(traj, k), k


def _force_stretch(item: ForceLimit, traj: KnotTrajectory, times: np.ndarray) -> float:
    """The least uniform stretch that brings the force limit ``item`` within its bound, from
    its per-sample stretch at ``times`` and at the knots (1 when none is needed or none helps:
    a static force beyond the bound)."""
    model, kt = traj.model, traj.knot_times
    per = item.stretch(model, traj.sample(times))
    at_knots = item.stretch(model, traj.sample(kt))
    k = 1.0
    for lab, series in per.items():
        if not (np.all(np.isfinite(series)) and np.all(np.isfinite(at_knots[lab]))):
            continue
        e = _rate_excess_bound(series**2 - 1, times, kt, at_knots[lab] ** 2 - 1)
        if e > 0:
            k = max(k, float(np.sqrt(1.0 + e)))
    return k


def binding(
    tr: Transcription,
    sol: NLPSolution,
    nlp_bounds: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    options: PlanOptions,
    violated: bool,
) -> Any:
    """Labels of the rows that bind (or, with ``violated``, are broken) at ``sol``.

    With ``violated``: the labels, most violated first (and ``"max_duration"`` when a phase
    hit it). Otherwise ``(labels, knots)``: the binding inequality rows' labels, most knots
    first, and per label the knots where it binds (equalities, such as a lower-mobility
    robot's ``constraint[i]``, always hold and are not listed).
    """
    _, _, lbg, ubg = nlp_bounds
    g = sol.g
    scale = 1.0 + np.maximum(
        np.where(np.isfinite(lbg), np.abs(lbg), 0), np.where(np.isfinite(ubg), np.abs(ubg), 0)
    )
    excess = np.maximum(lbg - g, g - ubg) / scale
    gap = np.minimum(np.abs(g - lbg), np.abs(ubg - g)) / scale
    per_label: dict[str, tuple[float, set[int]]] = {}
    for block in tr.rows.blocks:
        if not violated and block.equality:
            continue
        for lab in dict.fromkeys(block.labels):
            comps = [c for c, x in enumerate(block.labels) if x == lab]
            rows = block.index[:, comps]
            if violated:
                hit = (excess[rows] > 1e-6).any(axis=1)
                score = float(excess[rows].max(initial=0.0))
            else:
                inequality = lbg[rows] < ubg[rows]
                on = inequality & (gap[rows] < 1e-6) & (np.abs(sol.lam_g[rows]) > 1e-9)
                hit = on.any(axis=1)
                score = float(np.abs(sol.lam_g[rows][on]).sum())
            if np.any(hit):
                old = per_label.get(lab, (0.0, set()))
                knots = {int(k) for k in block.knots[hit]}
                per_label[lab] = (max(old[0], score), old[1] | knots)
    order = sorted(per_label, key=lambda k: (-per_label[k][0], k))
    if violated:
        if sol.x[tr.time_index].max() >= options.max_duration * (1 - 1e-6):
            order.append("max_duration")
        return order
    where = {k: tuple(sorted(per_label[k][1])) for k in order}
    order = sorted(order, key=lambda k: -len(where[k]))
    return order, where
