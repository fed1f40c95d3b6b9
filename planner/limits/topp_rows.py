"""The vocabulary of the fixed-path timing's lowering: what a limit sees, what it returns.

On a fixed path ``s in [0, 1]`` with ``x = sdot^2`` and ``u = sddot`` (constant on each grid
interval ``[s_i, s_i + delta_i]``, so ``x(s_i + theta delta_i) = x_i + 2 theta delta_i u``), a
quantity ``f(s)`` of the path (a motor coordinate, a foot, the platform position) moves with

.. math:: \\dot f = f'(s)\\,\\dot s, \\qquad \\ddot f = f'(s)\\,u + f''(s)\\,x .

At a check point ``theta`` of stage ``i``, with the lever ``l = 2 theta delta_i``, both are
functions of the stage variables ``(u_i, x_i)``:

* a **speed-type** limit ``|f'| sdot <= b`` is ``c (x_i + l u_i) <= 1`` with
  ``c = |f'|^2 / b^2`` (exact for a vector norm too);
* an **acceleration-type** limit ``|f' u + f'' x| <= b`` is the pair of half-planes
  ``+-((f' + l f'') u_i + f'' x_i) / b <= 1`` per component, and for a 2-D vector (a disk) the
  inscribed polygon of :func:`planner.limits.inscribed_polygon`:
  ``+-n_k . ((f' + l f'') u_i + f'' x_i) <= b cos(pi / P)``.

:meth:`~planner.limits.Limit.stage_rows` receives a :class:`StageContext` (the path
derivatives at every check point of every stage) and returns a :class:`StageRows`
contribution: acceleration-type rows ``A u + B x <= 1``, speed-type coefficients ``c``, and
the :class:`ChordTerm` records from which :mod:`planner.topp.certificate` bounds how far the
limit can be exceeded *between* check points. A path limit (travel, regions, margins, height,
tilt, cone) contributes nothing here (:meth:`StageRows.along_path`): a timing cannot change
it, so :func:`planner.topp.check.check_path` checks it on the path before the timing is solved.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Any, Literal, Protocol

import numpy as np

from ..errors import InvalidArgumentError

__all__ = [
    "ChordTerm",
    "FixedPath",
    "StageContext",
    "StageRows",
    "acceleration_rows",
    "speed_rows",
]

#: The splines a chord term can refer to: the motor spline ``q(s)`` or the platform position.
Source = Literal["motor", "position"]


class FixedPath(Protocol):
    """What the lowering reads of a path (:class:`~planner.trajectory.path.SplinePath`)."""

    def motor_derivatives(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``q(s)``, ``q'(s)``, ``q''(s)``, each ``(len(s), n_motors)``."""
        ...

    def pose_derivatives(self, s: np.ndarray) -> tuple[Any, np.ndarray, np.ndarray]:
        """Poses, path twists ``xi(s) = [omega'; p']`` and ``xi'(s)``, ``(len(s), 6)``."""
        ...

    def pose(self, s: np.ndarray) -> Any:
        """The poses at ``s`` (batched :class:`~screwkin.pose.Pose`)."""
        ...


@dataclass(frozen=True, eq=False)
class StageContext:
    """The path at the check points of every stage.

    ``T`` check points per stage (``theta = 0`` first; stages with fewer points repeat their
    ``theta = 1`` point), ``N`` stages.

    Attributes
    ----------
    model
        The robot model.
    path
        The path (:class:`FixedPath`).
    s
        ``(T, N)`` path parameter of each check point.
    lever
        ``(T, N)`` ``2 theta delta_i``: ``dx/du`` at the check point.
    dq, ddq
        ``(T, N, n_motors)`` motor derivatives ``q'(s)``, ``q''(s)`` (m per unit ``s``).
    polygon_sides
        Sides of the polygon that replaces a 2-D disk limit (:func:`acceleration_rows`).
    """

    model: Any
    path: FixedPath
    s: np.ndarray
    lever: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    polygon_sides: int = 16

    @cached_property
    def _twists(self) -> tuple[np.ndarray, np.ndarray]:
        _, xi, dxi = self.path.pose_derivatives(self.s.ravel())
        shape = (*self.s.shape, 6)
        return xi.reshape(shape), dxi.reshape(shape)

    @property
    def xi(self) -> np.ndarray:
        """``(T, N, 6)`` path twist ``[omega; p']`` per unit ``s`` (rad, m), evaluated once."""
        return self._twists[0]

    @property
    def dxi(self) -> np.ndarray:
        """``(T, N, 6)`` its ``s``-derivative ``[omega'; p'']``."""
        return self._twists[1]

    def pairs(self, x: np.ndarray) -> np.ndarray:
        """``(T, N, 2 F)`` motor values as ``(T, N, F, 2)`` foot vectors."""
        return x.reshape(*x.shape[:-1], -1, 2)


@dataclass(frozen=True)
class ChordTerm:
    """One limit's share of the discretisation bound (:mod:`planner.topp.certificate`).

    The limit is ``|f_g(s)|`` (speed) or ``|f_g'(s) u + f_g''(s) x|`` (acceleration) against
    ``bound_g``, with ``f_g`` the components ``groups[g]`` of the ``source`` spline (a cubic
    spline, so ``f'''`` is piecewise constant and its maxima are exact).

    Attributes
    ----------
    name
        The limit's family name (:attr:`planner.limits.Limit.name`).
    kind
        ``"speed"`` (factor ``sqrt(1 + gamma h^2)``) or ``"acceleration"``
        (``1 + alpha h^2 + beta h``).
    source
        ``"motor"`` (``q(s)``) or ``"position"`` (the platform position ``p(s)``).
    groups
        ``(k, g)`` component indices, one row per component of the limit.
    bound
        ``(k,)`` the bound the rows hold at the check points (for a polygon the inscribed
        ``b cos(pi / P)``: a face exceeded by ``e`` lets the disk be exceeded by ``e``).
    """

    name: str
    kind: Literal["speed", "acceleration"]
    source: Source
    groups: np.ndarray
    bound: np.ndarray


@dataclass(frozen=True)
class StageRows:
    """One limit's contribution to the stage constraints.

    Attributes
    ----------
    A, B
        ``(T, N, m)`` acceleration-type rows ``A u + B x <= C``, or ``None``.
    C
        ``(T, N, m)`` their right-hand sides, or ``None`` for ``C = 1`` (the rows of a limit
        with an offset, e.g. a force with its static part, are ``A u + B x <= 1 - offset``).
    c
        ``(T, N, k)`` speed-type coefficients ``c (x + lever u) <= 1``, or ``None``.
    terms
        The limit's :class:`ChordTerm` records.
    """

    A: np.ndarray | None = None
    B: np.ndarray | None = None
    C: np.ndarray | None = None
    c: np.ndarray | None = None
    terms: tuple[ChordTerm, ...] = ()

    @classmethod
    def along_path(cls) -> StageRows:
        """No rows: a path limit, checked along the path before the timing is solved."""
        return cls()


def _groups(k: int, g: int) -> np.ndarray:
    return np.arange(k * g).reshape(k, g)


def speed_rows(
    name: str,
    velocity: np.ndarray,
    bound: np.ndarray,
    source: Source = "motor",
    groups: np.ndarray | None = None,
) -> StageRows:
    """Rows of ``|f'_g| sdot <= bound_g``: ``c = |f'_g|^2 / bound_g^2``.

    Parameters
    ----------
    velocity
        ``(T, N, k, g)`` ``f'`` at the check points, ``k`` components of dimension ``g``.
    bound
        ``(k,)`` positive bounds (units of ``f`` per second).
    groups
        ``(k, g)`` indices of the components in the ``source`` spline (default consecutive).
    """
    b = np.asarray(bound, dtype=float)
    k, g = velocity.shape[-2:]
    c = (velocity[..., 0] / b) ** 2 if g == 1 else (velocity**2).sum(-1) / b**2
    groups = _groups(k, g) if groups is None else groups
    return StageRows(c=c, terms=(ChordTerm(name, "speed", source, groups, b),))


def acceleration_rows(
    name: str,
    ctx: StageContext,
    velocity: np.ndarray,
    curvature: np.ndarray,
    bound: np.ndarray,
    source: Source = "motor",
    groups: np.ndarray | None = None,
) -> StageRows:
    """Rows of ``|f'_g u + f''_g x| <= bound_g``: a box per scalar, a polygon per 2-D vector.

    Parameters
    ----------
    velocity, curvature
        ``(T, N, k, g)`` ``f'`` and ``f''`` at the check points (``g`` is 1 or 2).
    bound
        ``(k,)`` positive bounds (units of ``f`` per second squared).
    """
    b = np.asarray(bound, dtype=float)
    k, g = velocity.shape[-2:]
    Au = velocity + ctx.lever[..., None, None] * curvature
    if g == 1:
        effective = b
        A, B = Au[..., 0] / b, curvature[..., 0] / b
    elif g == 2:
        from .feet import inscribed_polygon  # feet imports this module

        normals, shrink = inscribed_polygon(ctx.polygon_sides)
        effective = b * shrink
        scale = effective[:, None]
        A = (np.einsum("tnfi,ki->tnfk", Au, normals) / scale).reshape(*Au.shape[:2], -1)
        B = (np.einsum("tnfi,ki->tnfk", curvature, normals) / scale).reshape(*Au.shape[:2], -1)
    else:
        raise InvalidArgumentError(
            name, f"acceleration rows take scalars or 2-D vectors, got {g}-D ones"
        )
    groups = _groups(k, g) if groups is None else groups
    term = ChordTerm(name, "acceleration", source, groups, effective)
    return StageRows(
        A=np.concatenate([A, -A], axis=-1), B=np.concatenate([B, -B], axis=-1), terms=(term,)
    )
