"""Upper bounds on the sizes a user can ask for, and a memory estimate before large allocations.

Every count that sets the size of an array or of an optimisation problem (knots, gridpoints,
path samples, simulation ticks, exported samples) has a documented upper bound here; the entry
points check them with :func:`check_count` and :func:`check_allocation` before allocating, so an
absurd request (``rate = 1e9`` Hz, ``dt = 1e-12`` s, ``knots = 10**8``) fails at once with an
:class:`~planner.errors.InvalidArgumentError` naming the argument and the bound, instead of
exhausting the memory.

The bounds are far above what the shipped robots need (tens of knots, hundreds of gridpoints,
thousands of ticks) and well below what a 16 GB machine can hold. The memory budget of one array
set, :data:`MAX_ALLOCATION_BYTES`, can be changed with ``$SCREWPLAN_MAX_BYTES`` (bytes).
"""

from __future__ import annotations

import math
import os
from typing import Any

import numpy as np

from .errors import InvalidArgumentError

__all__ = [
    "MAX_ALLOCATION_BYTES",
    "MAX_EXPORT_SAMPLES",
    "MAX_GRIDPOINTS",
    "MAX_KNOTS",
    "MAX_PATH_SAMPLES",
    "MAX_RATE_HZ",
    "MAX_TICKS",
    "check_allocation",
    "check_count",
    "max_allocation_bytes",
]

#: Knots of a free-path optimisation (an NLP of ~30 variables per knot; IPOPT's factorisation
#: grows faster than linearly).
MAX_KNOTS = 2000
#: Gridpoints of a time-optimal path parametrisation (as in :mod:`planner.topp.toppath`).
MAX_GRIDPOINTS = 20_000
#: Poses of a fixed path handed to the path parametrisation.
MAX_PATH_SAMPLES = 100_000
#: Control, sampling and export rates, Hz.
MAX_RATE_HZ = 1e5
#: Ticks of one closed-loop simulation (one QP each).
MAX_TICKS = 2_000_000
#: Samples of one exported trajectory (CSV/NPZ rows).
MAX_EXPORT_SAMPLES = 2_000_000
#: Default memory budget of one set of arrays, bytes (2 GiB).
MAX_ALLOCATION_BYTES = 2 * 1024**3

_ENV = "SCREWPLAN_MAX_BYTES"


def max_allocation_bytes() -> int:
    """The memory budget: ``$SCREWPLAN_MAX_BYTES`` when set to a positive integer, else
    :data:`MAX_ALLOCATION_BYTES`."""
    raw = os.environ.get(_ENV, "")
    try:
        value = int(raw)
    except ValueError:
        return MAX_ALLOCATION_BYTES
    return value if value > 0 else MAX_ALLOCATION_BYTES


def check_count(name: str, value: Any, *, low: int = 1, high: int) -> int:
    """``value`` as an ``int`` in ``[low, high]``.

    Parameters
    ----------
    name
        The argument's name, for the message.
    value
        An integer (a float with an integral value, e.g. ``1e3``, is accepted; ``bool`` is not).
    low, high
        Inclusive bounds.

    Raises
    ------
    InvalidArgumentError
        Naming ``name``, the bounds and the value.
    """
    ok = isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))
    if not ok and isinstance(value, (float, np.floating)) and math.isfinite(value):
        ok = float(value).is_integer()
    if not ok:
        raise InvalidArgumentError(name, f"expected an integer in [{low}, {high}], got {value!r}")
    if not low <= value <= high:
        shown = f"{value:.3g}" if abs(value) >= 1e6 else f"{int(value)}"
        raise InvalidArgumentError(
            name, f"must be in [{low}, {high}], got {shown}; the upper bound keeps memory bounded"
        )
    return int(value)


def check_allocation(
    name: str, count: float, bytes_per_item: float, limit: int | None = None
) -> int:
    """Check that ``count`` items of ``bytes_per_item`` fit the memory budget and the count bound.

    Parameters
    ----------
    name
        What sets the count (e.g. ``"duration / dt"``), for the message.
    count
        The number of items about to be allocated (may be a float, e.g. ``duration * rate``).
    bytes_per_item
        Bytes each item costs across the arrays allocated together.
    limit
        Largest count allowed, or ``None`` for the memory budget alone.

    Returns
    -------
    int
        ``ceil(count)``.

    Raises
    ------
    InvalidArgumentError
        When ``count`` is not finite, exceeds ``limit``, or the estimate exceeds
        :func:`max_allocation_bytes`; the message gives the count, the estimate and the bound.
    """
    if not math.isfinite(count) or count < 0:
        raise InvalidArgumentError(name, f"gives a count of {count!r}; expected a finite count")
    n = math.ceil(count)
    need = n * bytes_per_item
    budget = max_allocation_bytes()
    if limit is not None and n > limit:
        raise InvalidArgumentError(
            name, f"gives {n:.4g} items, more than the bound {limit:.4g} (about {_size(need)})"
        )
    if need > budget:
        raise InvalidArgumentError(
            name,
            f"gives {n:.4g} items, about {_size(need)}, over the memory budget {_size(budget)} "
            f"(${_ENV})",
        )
    return n


def _size(n_bytes: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if n_bytes < 1024 or unit == "PiB":
            return f"{n_bytes:.3g} {unit}"
        n_bytes /= 1024
    return f"{n_bytes:.3g} PiB"  # pragma: no cover - loop returns


# --------------------------------------------------------------------------------------------
# entry checks of the planners and the simulator (one call at each function's entry)


def check_gridpoints(gridpoints: Any, poses: Any) -> None:
    """Sizes of :func:`planner.topp.toppath.time_optimal_along_path`: at most
    :data:`MAX_GRIDPOINTS` gridpoints (a count or an array) and :data:`MAX_PATH_SAMPLES` poses."""
    if gridpoints is not None:
        if np.ndim(gridpoints) == 0:
            check_count("gridpoints", gridpoints, low=2, high=MAX_GRIDPOINTS)
        else:
            check_count("gridpoints", np.shape(gridpoints)[0], low=0, high=MAX_GRIDPOINTS)
    n_poses = _batch_length(poses)
    if n_poses is not None:
        check_count("poses", n_poses, low=0, high=MAX_PATH_SAMPLES)


def check_knots(knots: Any) -> None:
    """The knot count of :func:`planner.trajopt.plan.plan_trajectory`: at most
    :data:`MAX_KNOTS` (the lower bound depends on the phases and is checked there)."""
    if isinstance(knots, (int, np.integer)) and not isinstance(knots, bool) and knots > MAX_KNOTS:
        check_count("knots", knots, low=1, high=MAX_KNOTS)


#: Bytes per simulated tick and motor axis (q, v, u and the references), and per tick otherwise
#: (pose, references, noise, tick time, active set), float64.
_TICK_BYTES_PER_AXIS = 3 * 8
_TICK_BYTES = (3 + 9 + 3 + 9 + 6 + 6 + 1 + 1 + 1) * 8


def check_simulation(duration: float, dt: float, n_motors: int = 6) -> None:
    """Sizes of :func:`planner.control.simulate.simulate`: ``dt`` positive and finite, and
    ``duration / dt`` ticks within :data:`MAX_TICKS` and the memory budget."""
    if not (isinstance(dt, (int, float, np.floating)) and math.isfinite(dt) and dt > 0):
        raise InvalidArgumentError("dt", f"the controller period must be positive s, got {dt!r}")
    if not (math.isfinite(duration) and duration > 0):
        return  # the simulator's own check names it
    check_allocation(
        f"duration / dt ({duration:g} s / {dt:g} s)",
        duration / dt,
        _TICK_BYTES + n_motors * _TICK_BYTES_PER_AXIS,
        MAX_TICKS,
    )


def _batch_length(poses: Any) -> int | None:
    shape = getattr(getattr(poses, "position", None), "shape", None)
    if shape is not None and len(shape) >= 2:
        return int(shape[0])
    if isinstance(poses, (list, tuple)):
        return len(poses)
    return None
