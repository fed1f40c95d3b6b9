"""A local certificate of a timing: the rate limits bounded piece by piece, not by global maxima.

The chord certificate of :mod:`planner.topp.certificate` charges every check interval with the
largest ``|u|``, ``x``, ``|f'''|`` and kink of the whole path. Where a path bends sharply
(a polyline through waypoints, sampled and splined) that bound can stay far above the true
excess (400 % against 10 % on the sweep's tour) however many check points are added. This one
follows the pieces instead.

Cut ``[0, 1]`` at the timing's knots and at the spline breakpoints: on each segment ``u`` is a
constant, ``x = sdot^2`` is linear and every component of ``f`` (motor or position spline) is a
cubic with leading coefficient ``c_0``. So, with ``t`` along the segment,

* acceleration type ``a(t) = f'(t) u + f''(t) x(t)`` is a quadratic vector with leading
  coefficient ``15 c_0 u``;
* speed type ``|f'(t)| sdot(t)``: ``f'`` is a quadratic vector with leading coefficient
  ``3 c_0`` and ``x`` is linear, so ``|L(t)|^2 x(t)`` with ``L`` the chord of ``f'`` between
  two samples is a cubic, maximised exactly (ends and the roots of its derivative).

Each segment is sampled at ``samples + 1`` equally spaced points (spacing ``delta``). Between two
samples a quadratic ``w`` differs from its chord by ``w_2 (t - t_0)(t - t_1)``, at most
``|w_2| delta^2 / 4``, and a norm (or a polygon face ``n . w``, ``|n| = 1``) of the chord is at
most its larger end value. Hence, rigorously for every ``s``,

.. math::

    |a(t)| \\le \\max(|a(t_0)|, |a(t_1)|) + |a_2| \\delta^2 / 4, \\qquad
    |f'(t)|\\,\\dot s(t) \\le \\max_\\tau |L(\\tau)| \\sqrt{x(\\tau)}
    + 3 |c_0| \\frac{\\delta^2}{4} \\sqrt{\\max(x(t_0), x(t_1))} .

A foot-acceleration disk (a 2-D acceleration term) is bounded by its inscribed polygon's faces,
as in the stage rows, so a face exceeded by ``e`` lets the disk be exceeded by ``e``
(:class:`~planner.limits.topp_rows.ChordTerm`'s bound is the inscribed one).

A uniform stretch ``t -> k t`` of the timing divides every speed by ``k`` and every acceleration
by ``k^2`` (``sdot -> sdot / k``, ``sddot -> sddot / k^2``), exactly, so
:func:`stretch_factor` gives the smallest ``k`` that brings a local bound within a tolerance.
"""

from __future__ import annotations

import numpy as np

from ..limits.feet import inscribed_polygon
from ..limits.topp_rows import ChordTerm
from ..trajectory.path import PathTiming, SplinePath
from .certificate import DiscretisationBound

__all__ = ["LOCAL_SAMPLES", "local_bound", "segment_bounds", "stretch_factor", "stretched"]

#: Samples per segment (between consecutive timing knots or spline breakpoints).
LOCAL_SAMPLES = 8


def _segments(path: SplinePath, timing: PathTiming, samples: int) -> tuple[np.ndarray, ...]:
    """Sample points ``(S, samples + 1)``, ``x`` there, ``u`` ``(S,)``, spacing ``delta (S,)``
    and the spline piece ``(S,)`` of every segment."""
    edges = np.union1d(timing.s, path.s)
    mid = 0.5 * (edges[1:] + edges[:-1])
    knot = np.clip(np.searchsorted(timing.s, mid, side="right") - 1, 0, len(timing.sddot) - 1)
    piece = np.clip(np.searchsorted(path.s, mid, side="right") - 1, 0, len(path.s) - 2)
    theta = np.arange(samples + 1) / samples
    length = np.diff(edges)
    s = edges[:-1, None] + theta[None, :] * length[:, None]
    u = timing.sddot[knot]
    x = np.maximum(timing.sdot[knot, None] ** 2 + 2 * u[:, None] * (s - timing.s[knot, None]), 0)
    return s, x, u, length / samples, piece


def _group_norm(values: np.ndarray, groups: np.ndarray) -> np.ndarray:
    """``(..., k)`` norms of ``values[..., groups[g]]``."""
    picked = values[..., groups]
    return np.abs(picked[..., 0]) if groups.shape[1] == 1 else np.linalg.norm(picked, axis=-1)


def _chord_speed(v0: np.ndarray, v1: np.ndarray, x0: np.ndarray, x1: np.ndarray) -> np.ndarray:
    """``max_tau |v0 + (v1 - v0) tau| sqrt(x0 + (x1 - x0) tau)`` over ``tau in [0, 1]``.

    The square is the cubic ``p = (a + 2 b tau + c tau^2)(x0 + dx tau)``; its maximum is at an
    end or at a root of ``p'`` in the interval (closed form).
    """
    d = v1 - v0
    a, bb, c = (v0 * v0).sum(-1), (v0 * d).sum(-1), (d * d).sum(-1)
    dx = x1 - x0

    def p(tau: np.ndarray) -> np.ndarray:
        return (a + 2 * bb * tau + c * tau**2) * (x0 + dx * tau)

    qa, qb, qc = 3 * c * dx, 2 * (c * x0 + 2 * bb * dx), 2 * bb * x0 + a * dx
    best = np.maximum(p(np.zeros_like(a)), p(np.ones_like(a)))
    with np.errstate(divide="ignore", invalid="ignore"):
        root = np.sqrt(np.maximum(qb**2 - 4 * qa * qc, 0.0))
        quad = qa != 0
        candidates = (
            np.where(quad, (-qb + root) / (2 * qa), -qc / qb),
            np.where(quad, (-qb - root) / (2 * qa), -qc / qb),
        )
    for tau in candidates:
        inside = np.isfinite(tau) & (tau > 0) & (tau < 1)
        best = np.where(inside, np.maximum(best, p(np.where(inside, tau, 0.0))), best)
    return np.sqrt(np.maximum(best, 0.0))


def _term_factor(
    term: ChordTerm,
    spline: object,
    pts: tuple[np.ndarray, ...],
    polygon_sides: int,
) -> np.ndarray:
    """The local factors ``(S, k)`` of one term on every segment (module docstring)."""
    s, x, u, delta, piece = pts
    S, m = s.shape
    d1 = spline(s.ravel(), 1).reshape(S, m, -1)  # type: ignore[operator]
    c0 = spline.c[0][piece]  # type: ignore[attr-defined]  # (S, dims)
    err = (delta**2 / 4)[:, None, None]
    b = term.bound
    if term.kind == "speed":
        v = d1[..., term.groups]  # (S, m, k, g)
        chord = _chord_speed(v[:, :-1], v[:, 1:], x[:, :-1, None], x[:, 1:, None])
        lead = 3 * _group_norm(c0, term.groups)[:, None, :]
        sdot = np.sqrt(np.maximum(x[:, :-1], x[:, 1:]))[..., None]
        return (chord + lead * err * sdot).max(axis=1) / b
    d2 = spline(s.ravel(), 2).reshape(S, m, -1)  # type: ignore[operator]
    acc = d1 * u[:, None, None] + d2 * x[..., None]
    lead = 15 * np.abs(u)[:, None, None] * _group_norm(c0, term.groups)[:, None, :]
    if term.groups.shape[1] == 1:
        value = np.abs(acc[..., term.groups[:, 0]])
    else:
        normals, _ = inscribed_polygon(polygon_sides)
        faces = np.einsum("smkg,fg->smkf", acc[..., term.groups], normals)
        value = np.abs(faces).max(axis=-1)
    top = np.maximum(value[:, :-1], value[:, 1:]) + lead * err
    return top.max(axis=1) / b


def local_bound(
    path: SplinePath,
    timing: PathTiming,
    terms: tuple[ChordTerm, ...],
    foot_polygon_sides: int = 16,
    samples: int = LOCAL_SAMPLES,
) -> DiscretisationBound:
    """Factors ``f`` such that every rate limit of ``terms`` holds everywhere within ``f`` times
    itself along ``timing`` (a rigorous bound, module docstring).

    Returns a :class:`DiscretisationBound` with ``method = "local"``: ``spacing`` is the largest
    sample spacing, ``factors`` per family; it has no chord terms (``speed_terms`` and
    ``accel_terms`` are empty), so it says nothing about another grid.
    """
    return segment_bounds(path, timing, terms, foot_polygon_sides, samples)[0]


def segment_bounds(
    path: SplinePath,
    timing: PathTiming,
    terms: tuple[ChordTerm, ...],
    foot_polygon_sides: int = 16,
    samples: int = LOCAL_SAMPLES,
) -> tuple[DiscretisationBound, np.ndarray, np.ndarray]:
    """:func:`local_bound`, the largest excess ``f - 1`` on each segment ``(S,)`` and the
    segments' midpoints ``(S,)`` (to tell where to add check points)."""
    pts = _segments(path, timing, samples)
    splines = {"motor": path.q, "position": path.position_spline}
    per = {
        term.name: _term_factor(term, splines[term.source], pts, foot_polygon_sides)
        for term in terms
    }
    s = pts[0]
    worst = np.full(len(s), -np.inf)
    for f in per.values():
        worst = np.maximum(worst, f.max(axis=1) - 1)
    factors = {name: f.max(axis=0) for name, f in per.items()}
    bound = DiscretisationBound(
        float(pts[3].max()), factors, np.zeros(0), np.zeros((0, 2)), method="local"
    )
    return bound, worst, 0.5 * (s[:, 0] + s[:, -1])


def stretch_factor(
    bound: DiscretisationBound, terms: tuple[ChordTerm, ...], tolerance: float
) -> float:
    """The smallest ``k >= 1`` with which the stretched timing's factors are ``<= 1 + tol``:
    ``max(f_speed / (1 + tol), sqrt(f_accel / (1 + tol)))`` (a hair above, against rounding)."""
    k = 1.0
    for term in terms:
        f = float(np.max(bound.factors[term.name]))
        need = f / (1 + tolerance) if term.kind == "speed" else np.sqrt(f / (1 + tolerance))
        k = max(k, need * (1 + 1e-9))
    return k


def stretched(timing: PathTiming, k: float) -> PathTiming:
    """``timing`` run ``k`` times slower: ``t -> k t``, ``sdot / k``, ``sddot / k^2``."""
    return PathTiming(timing.s, timing.times * k, timing.sdot / k, timing.sddot / k**2)
