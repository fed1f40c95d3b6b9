"""How far a timing can exceed its limits between the points where they are enforced.

Between check points ``h`` apart a limit ``g(s) <= 1`` can be exceeded by the chord error of
``g``: ``h^2/8 max|g''|`` plus ``h/4`` times the kinks of ``g'``, which the cubic splines put at
their knots (their third derivative jumps there). With ``x = sdot^2`` linear in ``s`` (slope
``2u``) and ``f'''`` piecewise constant, for a limit on the components ``f`` of a spline
(:class:`~planner.limits.topp_rows.ChordTerm`):

* acceleration type ``g = |f' u + f'' x| / b``: ``|g''| <= 5 |u| |f'''| / b``, and ``g'``
  jumps by at most ``x |[f''']| / b`` at a knot: factor ``1 + alpha h^2 + beta h`` with
  ``alpha = 5 |u| max|f'''| / (8 b)``, ``beta = 2 x kink / (8 b)``;
* speed type ``g = |f'|^2 x / b^2``:
  ``|g''| <= (2 (|f''|^2 + |f'| |f'''|) x + 8 |u| |f'| |f''|) / b^2`` and ``g'`` has no kink, so
  ``|f'| sdot <= b sqrt(1 + gamma h^2)`` with ``gamma = max|g''| / 8``;
* for vectors (a foot, the platform position) the same with norms of the component-wise
  maxima; a polygon face exceeded by ``e`` lets its disk be exceeded by ``e`` (the
  :class:`ChordTerm` bound is already the inscribed one).

:func:`discretisation_bound` evaluates these with the largest ``|u|``, ``x``, check spacing and
spline derivatives over the whole path: a certificate, conservative (it charges the largest
kink to every check interval, even where the knots are gridpoints). ``|f'|`` and ``|f''|`` are
maximised exactly on each spline piece (``f''`` linear: ends; ``f'`` quadratic: ends and
vertex), so the bound holds for every ``s``, not only at samples.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import CubicSpline

from ..limits import LimitSet, MotorLimits
from ..limits.topp_rows import ChordTerm
from ..trajectory.path import PathTiming, SplinePath
from .rows import stage_constraints, topp_limits

__all__ = ["DiscretisationBound", "discretisation_bound"]


@dataclass(frozen=True)
class DiscretisationBound:
    """Factors ``f >= 1`` such that every limit holds everywhere to within ``f`` times itself.

    Attributes
    ----------
    spacing
        Largest distance in ``s`` between two neighbouring check points.
    factors
        Per limit family (``"velocity"``, ``"foot_acceleration"``, ``"platform_speed"``, ...)
        the factor of each component, e.g. ``|qdot_j| <= factors["velocity"][j] v_j``.
    speed_terms
        ``gamma`` of every speed-type component: factor ``sqrt(1 + gamma h^2)``.
    accel_terms
        ``(m, 2)`` ``(alpha, beta)`` of every acceleration-type component: factor
        ``1 + alpha h^2 + beta h`` (``h`` the check spacing).
    sampled
        Per limit family without a chord term (the motor forces, :mod:`planner.limits.force`)
        the largest relative excess found at the midpoints between the check points by
        :func:`planner.topp.solve.solve_timing_adaptive`: a sample, not a certificate; not part
        of :attr:`excess`. Empty when there is no such limit (or the bound was not made by the
        adaptive solve).
    method
        ``"chord"`` (this module's bound, from the chord terms) or ``"local"`` (the segment by
        segment bound of :func:`planner.topp.local_bound.local_bound`, which has no chord
        terms: ``speed_terms`` and ``accel_terms`` are empty).
    stretch
        The uniform time stretch ``k >= 1`` (``t -> k t``) applied to the solved timing so that
        it holds this bound (1 for none; :func:`planner.topp.solve.solve_timing_adaptive`).
    """

    spacing: float
    factors: dict[str, np.ndarray]
    speed_terms: np.ndarray
    accel_terms: np.ndarray
    sampled: dict[str, float] = field(default_factory=dict)
    method: str = "chord"
    stretch: float = 1.0

    def factor(self, name: str) -> np.ndarray | None:
        """The factors of family ``name``, or ``None`` when that limit is not set."""
        return self.factors.get(name)

    @property
    def excess(self) -> float:
        """The largest relative amount by which any limit can be exceeded (``max f - 1``)."""
        if not self.factors:
            return 0.0
        return float(max(np.max(f) for f in self.factors.values()) - 1.0)

    def spacing_for(self, tolerance: float) -> float:
        """The largest check spacing at which every factor is ``<= 1 + tolerance``.

        Keeps ``|u|`` and ``x`` of this timing; ``inf`` when no limit can be exceeded (and for a
        ``"local"`` bound, which has no chord terms).
        """
        h = np.inf
        gamma = self.speed_terms[self.speed_terms > 0]
        if len(gamma):
            h = min(h, float(np.sqrt(((1 + tolerance) ** 2 - 1) / gamma.max())))
        alpha, beta = self.accel_terms[:, 0], self.accel_terms[:, 1]
        live = (alpha > 0) | (beta > 0)
        if np.any(live):
            a, b = alpha[live], beta[live]
            # Positive root of alpha h^2 + beta h = tolerance, in the form without cancellation.
            h = min(h, float(np.min(2 * tolerance / (b + np.sqrt(b**2 + 4 * a * tolerance)))))
        return h


def spline_maxima(spline: CubicSpline) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per spline piece: ``max |f'|``, ``max |f''|`` ``(P, n)``, ``f''' (P, n)`` and the knots.

    ``f''`` is linear on a piece (largest at an end), ``f'`` quadratic (at an end or at its
    vertex); ``f'''`` is constant on a piece (signed); the interior knots are ``(P - 1,)``.
    """
    c = spline.c  # (4, P, n): c0 t^3 + c1 t^2 + c2 t + c3 on each piece
    bp = spline.x
    L = np.diff(bp)[:, None]
    dq_ends = spline(bp, 1)
    ddq_ends = spline(bp, 2)
    M1 = np.maximum(np.abs(dq_ends[:-1]), np.abs(dq_ends[1:]))
    c0, c1, c2 = c[0], c[1], c[2]
    with np.errstate(divide="ignore", invalid="ignore"):
        t_star = np.where(c0 != 0, -c1 / (3 * np.where(c0 != 0, c0, 1.0)), -1.0)
        at_vertex = np.abs(c2 - c1**2 / (3 * np.where(c0 != 0, c0, 1.0)))
    inside = (t_star > 0) & (t_star < L)
    M1 = np.where(inside, np.maximum(M1, at_vertex), M1)
    M2 = np.maximum(np.abs(ddq_ends[:-1]), np.abs(ddq_ends[1:]))
    D3 = 6 * c0
    return M1, M2, D3, bp[1:-1]


def _kinks_per_interval(jumps: np.ndarray, knots: np.ndarray, checks: np.ndarray) -> np.ndarray:
    """Largest total kink ``(k,)`` in one check interval, at least the largest single kink.

    ``jumps (P - 1, k)`` at ``knots``; a knot on a check point splits two intervals, where the
    chord error is zero at the kink itself, but it is charged anyway (conservative).
    """
    if len(knots) == 0:
        return np.zeros(jumps.shape[1])
    largest = jumps.max(axis=0)
    idx = np.clip(np.searchsorted(checks, knots, side="right") - 1, 0, len(checks) - 2)
    sums = np.zeros((len(checks) - 1, jumps.shape[1]))
    np.add.at(sums, idx, jumps)
    return np.maximum(largest, sums.max(axis=0))


def _group_norm(values: np.ndarray, groups: np.ndarray) -> np.ndarray:
    """``(P, k)`` norms of ``values[:, groups[g]]`` (absolute values for scalar groups)."""
    picked = values[:, groups]  # (P, k, g)
    return np.abs(picked[..., 0]) if groups.shape[1] == 1 else np.linalg.norm(picked, axis=-1)


def _term_factors(
    term: ChordTerm,
    maxima: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    checks: np.ndarray,
    h: float,
    u: float,
    x: float,
) -> tuple[np.ndarray, np.ndarray]:
    """``(factors (k,), gamma (k,) or (alpha, beta) (k, 2))`` of one chord term."""
    M1, M2, D3, knots = maxima
    F3 = _group_norm(D3, term.groups)
    f3 = F3.max(axis=0)
    b = term.bound
    if term.kind == "speed":
        F1 = _group_norm(M1, term.groups)
        F2 = _group_norm(M2, term.groups)
        f1, f2 = F1.max(axis=0), F2.max(axis=0)
        gamma = ((2 * f2**2 + 2 * f1 * f3) * x + 8 * u * (F1 * F2).max(axis=0)) / (8 * b**2)
        return np.sqrt(1 + gamma * h**2), gamma
    jumps = _group_norm(np.diff(D3, axis=0), term.groups)
    kink = _kinks_per_interval(jumps, knots, checks)
    ab = np.stack([5 * u * f3, 2 * x * kink], axis=1) / (8 * b[:, None])
    return 1 + ab[:, 0] * h**2 + ab[:, 1] * h, ab


def discretisation_bound(
    path: SplinePath,
    limits: LimitSet | MotorLimits,
    timing: PathTiming,
    interior_checks: int = 1,
    foot_polygon_sides: int = 16,
    terms: tuple[ChordTerm, ...] | None = None,
) -> DiscretisationBound:
    """Certified bound on how far ``timing`` along ``path`` can exceed ``limits`` anywhere.

    The limits hold at the check points (both ends and ``interior_checks`` equally spaced
    interior points of every grid interval of ``timing.s``); between them each limit deviates
    from its chord by at most ``h^2/8 max|g''| + h/4 (kinks of g')`` (module docstring), with
    the largest ``|u| = |sddot|``, ``x = sdot^2``, check spacing ``h`` and spline derivatives
    over the whole path.

    Parameters
    ----------
    terms
        The limits' chord terms, when the caller has them from the stage constraints of this
        solve; by default they are lowered again from ``limits``.
    """
    limits = topp_limits(path.model, limits)
    if terms is None:
        terms = stage_constraints(path, limits, timing.s[[0, -1]], 0, foot_polygon_sides).terms
    grid = timing.s
    theta = np.arange(interior_checks + 1) / (interior_checks + 1)
    checks = np.append((grid[:-1, None] + theta[None, :] * np.diff(grid)[:, None]).ravel(), 1.0)
    h = float(np.diff(grid).max() / (interior_checks + 1))
    u = float(np.abs(timing.sddot).max())
    x = float((timing.sdot**2).max())
    splines = {"motor": path.q, "position": path.position_spline}
    maxima: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = {}
    factors: dict[str, np.ndarray] = {}
    speed, accel = [np.zeros(0)], [np.zeros((0, 2))]
    for term in terms:
        if term.source not in maxima:
            maxima[term.source] = spline_maxima(splines[term.source])
        f, coeffs = _term_factors(term, maxima[term.source], checks, h, u, x)
        factors[term.name] = f
        (speed if term.kind == "speed" else accel).append(coeffs)
    return DiscretisationBound(h, factors, np.concatenate(speed), np.concatenate(accel))
