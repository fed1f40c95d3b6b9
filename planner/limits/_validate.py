"""Validation of the numbers given to the limit constructors."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import InvalidLimitsError

__all__ = ["length_of", "per_axis", "positive"]


def length_of(value: Any, name: str) -> int | None:
    """Length of a one-dimensional ``value`` (``None`` for a scalar or ``None``)."""
    if value is None:
        return None
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidLimitsError(
            name, f"expected a number or a list of numbers, got {value!r}"
        ) from exc
    if arr.ndim == 0:
        return None
    if arr.ndim != 1 or arr.size == 0:
        raise InvalidLimitsError(
            name, f"expected a number or a flat list of numbers, got {value!r}"
        )
    return int(arr.size)


def per_axis(value: Any, n: int, name: str, *, allow_inf: bool = False) -> np.ndarray:
    """``value`` as a read-only float64 array of ``n`` entries (a scalar is repeated)."""
    try:
        arr = np.broadcast_to(np.asarray(value, dtype=float), (n,)).copy()
    except (TypeError, ValueError) as exc:
        raise InvalidLimitsError(name, f"expected a number or {n} numbers, got {value!r}") from exc
    if np.any(np.isnan(arr)) or (not allow_inf and not np.all(np.isfinite(arr))):
        raise InvalidLimitsError(name, f"must be finite numbers, got {arr}")
    arr.setflags(write=False)
    return arr


def positive(value: Any, n: int, name: str, what: str = "axis") -> np.ndarray:
    """:func:`per_axis`, every entry positive."""
    arr = per_axis(value, n, name)
    if np.any(arr <= 0):
        raise InvalidLimitsError(name, f"must be positive on every {what}, got {arr}")
    return arr
