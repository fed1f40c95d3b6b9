"""Workspace maps: the reachable and the singularity-free sets on a grid of poses.

Two grids at a fixed platform orientation ``R``:

* :func:`workspace_slice`: positions ``(x, y, height)`` on an ``x-y`` grid (an area, m^2);
* :func:`workspace_volume`: positions ``(x, y, z)`` on a 3-D grid (a volume, m^3).

Every grid point is evaluated in one vectorised pass (in chunks) through the model's batch
method, so any model that offers it works (:class:`BatchKinematicModel`)::

    model.evaluate_batch(positions (N, 3), rotations (N, 3, 3)) -> BatchKinematics

returning ``q (N, n_motors)``, ``inverse_margins (N, n_limbs)``, ``forward_margin (N,)`` and
``reachable (N,)`` (bool), with margins 0 where unreachable and never NaN
(:class:`~screwkin.manipulators.base.BatchKinematics`).

A pose is *reachable* when every limb reaches it and, if ``motor_bounds`` are given, every motor
coordinate lies within them. It is *singularity-free* for thresholds ``(inverse, forward)`` when
it is reachable and

.. math:: \\min_i m_{inv,i} \\ge \\text{inverse},\\quad m_{fwd} \\ge \\text{forward},\\quad
          \\min_i m_{inv,i} > 0,\\quad m_{fwd} > 0 .

Areas and volumes are estimated by giving each grid point the cell of the points nearest to it
along each axis (Voronoi widths ``(x_{k+1} - x_{k-1}) / 2``, half a step at the two ends), so a
full mask measures exactly the grid's extent and the error of a set's measure is of the order of
its boundary times the step. Nothing here plots (plotting belongs to the planner/CLI layer).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from .errors import InvalidInputError
from .manipulators.base import BatchKinematics
from .pose import Pose

__all__ = [
    "CHUNK",
    "BatchKinematicModel",
    "WorkspaceMap",
    "cell_widths",
    "workspace_slice",
    "workspace_volume",
]

#: Poses evaluated per call of the model's batch method (bounds the memory of large grids).
CHUNK = 1 << 16


@runtime_checkable
class BatchKinematicModel(Protocol):
    """What the workspace tools need from a model: IK and margins of many poses at once."""

    def evaluate_batch(self, positions: np.ndarray, rotations: np.ndarray) -> BatchKinematics:
        """IK and margins of ``N`` poses; unreachable poses flagged, margins 0 there."""
        ...


@dataclass(frozen=True)
class WorkspaceMap:
    """Reachability and singularity margins on a grid of positions at one orientation.

    Attributes
    ----------
    axes
        Grid coordinates per dimension, metres: ``(x, y)`` for a slice, ``(x, y, z)`` for a
        volume; each 1-D and strictly increasing.
    axis_names
        ``("x", "y")`` or ``("x", "y", "z")``.
    rotation
        The fixed platform orientation, ``(3, 3)``.
    height
        ``z`` of a slice, metres (``None`` for a volume).
    reachable
        Bool array of the grid's shape (``indexing="ij"``: ``reachable[i, j]`` is at
        ``(x[i], y[j])``).
    inverse_margins
        Per-limb inverse margins, grid shape + ``(n_limbs,)``; 0 where unreachable.
    forward_margin
        Forward margin, grid shape; 0 where unreachable.
    cell
        Area (m^2) or volume (m^3) given to each grid point, grid shape (see the module
        docstring).
    """

    axes: tuple[np.ndarray, ...]
    axis_names: tuple[str, ...]
    rotation: np.ndarray
    height: float | None
    reachable: np.ndarray
    inverse_margins: np.ndarray
    forward_margin: np.ndarray
    cell: np.ndarray

    @property
    def shape(self) -> tuple[int, ...]:
        """Grid shape."""
        return self.reachable.shape

    @property
    def unit(self) -> str:
        """``"m^2"`` for a slice, ``"m^3"`` for a volume."""
        return f"m^{len(self.axes)}"

    @property
    def inverse_margin(self) -> np.ndarray:
        """Smallest per-limb inverse margin at each grid point (0 where unreachable)."""
        return self.inverse_margins.min(axis=-1)

    def free(self, margin: Any = None) -> np.ndarray:
        """Singularity-free mask for a pair of thresholds.

        Parameters
        ----------
        margin
            Anything with attributes ``inverse`` and ``forward`` (e.g.
            ``planner.SingularityMargin``), a pair ``(inverse, forward)``, or ``None`` for
            ``(0, 0)`` (merely non-singular).

        Returns
        -------
        numpy.ndarray
            Bool, grid shape: reachable, ``min_i m_inv,i >= inverse`` and ``m_fwd >= forward``,
            both margins strictly positive.

        Raises
        ------
        InvalidInputError
            If the thresholds are not finite numbers in ``[0, 1]``.
        """
        inverse, forward = _thresholds(margin)
        m_inv = self.inverse_margin
        return (
            self.reachable
            & (m_inv >= inverse)
            & (self.forward_margin >= forward)
            & (m_inv > 0)
            & (self.forward_margin > 0)
        )

    def measure(self, mask: np.ndarray | None = None) -> float:
        """Area (m^2) or volume (m^3) of ``mask`` (default: the reachable set).

        Raises
        ------
        InvalidInputError
            If ``mask`` does not have the grid's shape.
        """
        mask = self.reachable if mask is None else np.asarray(mask, dtype=bool)
        if mask.shape != self.shape:
            raise InvalidInputError(
                "mask", f"expected the grid shape {self.shape}, got {mask.shape}"
            )
        return float(self.cell[mask].sum())

    def free_measure(self, margin: Any = None) -> float:
        """Area or volume of the singularity-free set for ``margin`` (see :meth:`free`)."""
        return self.measure(self.free(margin))


def cell_widths(axis: np.ndarray) -> np.ndarray:
    """Voronoi widths of grid points on a line, clipped to the grid's span (sum = span)."""
    mid = (axis[1:] + axis[:-1]) / 2
    return np.diff(np.concatenate([axis[:1], mid, axis[-1:]]))


def workspace_slice(
    model: BatchKinematicModel,
    x: Any,
    y: Any,
    height: float,
    rotation: Any = None,
    *,
    motor_bounds: Any = None,
    chunk: int = CHUNK,
) -> WorkspaceMap:
    """Reachable set and margins on the ``x-y`` grid at ``z = height`` and a fixed orientation.

    Parameters
    ----------
    model
        Any :class:`BatchKinematicModel`.
    x, y
        Grid coordinates, metres; 1-D, at least two points each, strictly increasing.
    height
        ``z`` of the platform reference point, metres.
    rotation
        Platform orientation ``(3, 3)`` (default identity).
    motor_bounds
        ``None``, a pair ``(lower, upper)`` of scalars or ``(n_motors,)`` arrays, or an object
        with ``lower`` and ``upper`` (e.g. ``planner.MotorLimits``): poses whose motor
        coordinates leave the bounds count as unreachable.
    chunk
        Poses per call of ``model.evaluate_batch``.

    Returns
    -------
    WorkspaceMap
        With ``axes = (x, y)``; ``measure()`` in m^2.

    Raises
    ------
    InvalidInputError
        On a malformed axis, height, rotation, bounds or chunk size.
    """
    xs, ys = _axis(x, "x"), _axis(y, "y")
    z = np.asarray(height, dtype=float)
    if z.shape != () or not np.isfinite(z):
        raise InvalidInputError("height", f"expected one finite number (metres), got {height!r}")
    return _evaluate(model, (xs, ys), ("x", "y"), float(z), rotation, motor_bounds, chunk)


def workspace_volume(
    model: BatchKinematicModel,
    x: Any,
    y: Any,
    z: Any,
    rotation: Any = None,
    *,
    motor_bounds: Any = None,
    chunk: int = CHUNK,
) -> WorkspaceMap:
    """Reachable set and margins on the ``x-y-z`` grid at a fixed orientation.

    Parameters are those of :func:`workspace_slice`, with ``z`` a third grid axis (metres)
    instead of ``height``; ``measure()`` is in m^3.
    """
    axes = (_axis(x, "x"), _axis(y, "y"), _axis(z, "z"))
    return _evaluate(model, axes, ("x", "y", "z"), None, rotation, motor_bounds, chunk)


# -- internals ---------------------------------------------------------------------------------


def _axis(values: Any, name: str) -> np.ndarray:
    try:
        a = np.asarray(values, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(name, "expected a 1-D array of coordinates (metres)") from exc
    if a.ndim != 1 or a.size < 2:
        raise InvalidInputError(name, f"expected a 1-D grid of at least 2 points, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InvalidInputError(name, "contains NaN or infinite entries")
    if np.any(np.diff(a) <= 0):
        raise InvalidInputError(name, "must be strictly increasing (e.g. np.linspace(lo, hi, n))")
    return a


def _thresholds(margin: Any) -> tuple[float, float]:
    if margin is None:
        pair = (0.0, 0.0)
    elif hasattr(margin, "inverse") and hasattr(margin, "forward"):
        pair = (margin.inverse, margin.forward)
    else:
        try:
            inverse, forward = margin
        except (TypeError, ValueError) as exc:
            raise InvalidInputError(
                "margin", "expected an object with .inverse and .forward, or a pair"
            ) from exc
        pair = (inverse, forward)
    try:
        values = (float(pair[0]), float(pair[1]))
    except (TypeError, ValueError, IndexError) as exc:
        raise InvalidInputError("margin", f"thresholds must be two numbers, got {pair!r}") from exc
    if not all(np.isfinite(v) and 0 <= v <= 1 for v in values):
        raise InvalidInputError("margin", f"thresholds must lie in [0, 1], got {values}")
    return values


def _chunk(chunk: Any) -> int:
    """``chunk`` as a positive number of poses per batch call (an integer, or an integral float)."""
    if isinstance(chunk, bool | np.bool_) or not isinstance(chunk, int | np.integer | float):
        raise InvalidInputError("chunk", f"must be a positive integer, got {chunk!r}")
    if not (np.isfinite(chunk) and chunk == int(chunk) and chunk >= 1):
        raise InvalidInputError("chunk", f"must be a positive integer, got {chunk!r}")
    return int(chunk)


def _parse_bounds(motor_bounds: Any) -> tuple[np.ndarray, np.ndarray] | None:
    """``(lower, upper)`` float arrays (scalars or 1-D) of ``motor_bounds``, checked for NaN and
    ``lower <= upper`` wherever both are given; their length is checked by :func:`_bounds`."""
    if motor_bounds is None:
        return None
    if hasattr(motor_bounds, "lower") and hasattr(motor_bounds, "upper"):
        lower, upper = motor_bounds.lower, motor_bounds.upper
    else:
        try:
            lower, upper = motor_bounds
        except (TypeError, ValueError) as exc:
            raise InvalidInputError(
                "motor_bounds", "expected (lower, upper) or an object with .lower and .upper"
            ) from exc
    try:
        lo = np.asarray(lower, dtype=float)
        hi = np.asarray(upper, dtype=float)
        lo, hi = np.broadcast_arrays(lo, hi)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(
            "motor_bounds", "lower and upper must be scalars or (n_motors,) arrays of numbers"
        ) from exc
    if lo.ndim > 1:
        raise InvalidInputError(
            "motor_bounds", f"lower and upper must be scalars or (n_motors,) arrays, got {lo.shape}"
        )
    if np.any(np.isnan(lo)) or np.any(np.isnan(hi)) or np.any(lo > hi):
        raise InvalidInputError("motor_bounds", f"need lower <= upper, got {lo} and {hi}")
    return lo, hi


def _bounds(
    parsed: tuple[np.ndarray, np.ndarray] | None, n_motors: int
) -> tuple[np.ndarray, np.ndarray] | None:
    """The parsed bounds broadcast to ``(n_motors,)``."""
    if parsed is None:
        return None
    try:
        return np.broadcast_to(parsed[0], (n_motors,)), np.broadcast_to(parsed[1], (n_motors,))
    except ValueError as exc:
        raise InvalidInputError(
            "motor_bounds",
            f"lower and upper must be scalars or ({n_motors},) arrays, got {parsed[0].shape}",
        ) from exc


def _evaluate(
    model: Any,
    axes: tuple[np.ndarray, ...],
    names: tuple[str, ...],
    height: float | None,
    rotation: Any,
    motor_bounds: Any,
    chunk: int,
) -> WorkspaceMap:
    if not isinstance(model, BatchKinematicModel):
        raise InvalidInputError(
            "model",
            f"{type(model).__name__} has no evaluate_batch(positions, rotations); the workspace "
            f"tools need a model with the batch IK + margins method",
        )
    step = _chunk(chunk)
    parsed = _parse_bounds(motor_bounds)
    n_motors = getattr(model, "n_motors", None)
    # With the model's motor count, the bounds are checked in full before any pose is evaluated;
    # a model without one has them sized from its first batch's q.
    bounds = _bounds(parsed, int(n_motors)) if isinstance(n_motors, int | np.integer) else None
    R = np.eye(3) if rotation is None else Pose(np.zeros(3), rotation).rotation
    grids = np.meshgrid(*axes, indexing="ij")
    shape = grids[0].shape
    columns = [g.reshape(-1) for g in grids]
    if height is not None:
        columns.append(np.full(columns[0].shape, height))
    positions = np.stack(columns, axis=-1)
    n = positions.shape[0]
    reachable = np.empty(n, dtype=bool)
    parts_inv: list[np.ndarray] = []
    parts_fwd: list[np.ndarray] = []
    for start in range(0, n, step):
        P = positions[start : start + step]
        out = model.evaluate_batch(P, np.broadcast_to(R, (P.shape[0], 3, 3)))
        ok = np.asarray(out.reachable, dtype=bool).copy()
        q = np.asarray(out.q, dtype=float)
        if start == 0 and bounds is None:
            bounds = _bounds(parsed, q.shape[-1])
        if bounds is not None:
            ok &= np.all((q >= bounds[0]) & (q <= bounds[1]), axis=-1)
        reachable[start : start + step] = ok
        parts_inv.append(np.where(ok[:, None], out.inverse_margins, 0.0))
        parts_fwd.append(np.where(ok, out.forward_margin, 0.0))
    inverse = np.concatenate(parts_inv).reshape((*shape, -1))
    forward = np.concatenate(parts_fwd).reshape(shape)
    widths = [cell_widths(a) for a in axes]
    cell = widths[0]
    for w in widths[1:]:
        cell = np.multiply.outer(cell, w)
    return WorkspaceMap(
        axes=axes,
        axis_names=names,
        rotation=R,
        height=height,
        reachable=reachable.reshape(shape),
        inverse_margins=inverse,
        forward_margin=forward,
        cell=cell,
    )
