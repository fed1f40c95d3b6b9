"""The one place that knows both numpy and CasADi.

Kinematic functions in :mod:`screwkin` are written once against the small set of operations
below. Numeric inputs are float64 numpy arrays whose *last* axis is the vector axis, so every
function broadcasts over leading batch axes (``(..., 6)`` screws, ``(..., 3)`` points,
``(..., 3, 3)`` rotations). Symbolic inputs are CasADi ``SX`` or ``MX`` column vectors
(``6 x 1``, ``3 x 1``) and ``3 x 3`` matrices; batching does not apply to them.

A CasADi ``DM`` is numeric: it is converted to numpy on entry.
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

from .errors import InvalidInputError

Symbolic = (ca.SX, ca.MX)

__all__ = [
    "Symbolic",
    "as_matrix",
    "as_vector",
    "concat",
    "cross",
    "dot",
    "head",
    "is_symbolic",
    "matvec",
    "norm",
    "sqrt",
    "stack_rows",
    "tail",
]


def is_symbolic(*xs: Any) -> bool:
    """Return True if any argument is a CasADi ``SX`` or ``MX`` expression."""
    return any(isinstance(x, Symbolic) for x in xs)


def as_vector(x: Any, n: int, name: str) -> Any:
    """Validate a vector argument of length ``n``.

    Numeric input becomes a float64 array of shape ``(..., n)`` with finite entries; symbolic
    input becomes an ``n x 1`` column.

    Raises
    ------
    InvalidInputError
        On a wrong shape, a non-numeric value, NaN or infinity.
    """
    if isinstance(x, Symbolic):
        if x.shape == (n, 1):
            return x
        if x.shape == (1, n):
            return x.T
        raise InvalidInputError(name, f"expected a {n}-vector, got a CasADi {x.shape} expression")
    if isinstance(x, ca.DM):
        x = x.full().reshape(-1)
    try:
        arr = np.asarray(x, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(name, f"expected a {n}-vector of numbers, got {x!r}") from exc
    if arr.ndim == 0 or arr.shape[-1] != n:
        raise InvalidInputError(name, f"expected shape (..., {n}), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InvalidInputError(name, "contains NaN or infinite entries")
    return arr


def as_matrix(x: Any, shape: tuple[int, int], name: str) -> Any:
    """Validate a matrix argument of the given shape (numeric: ``(..., r, c)``)."""
    if isinstance(x, Symbolic):
        if x.shape == shape:
            return x
        raise InvalidInputError(name, f"expected a {shape} matrix, got a CasADi {x.shape} one")
    if isinstance(x, ca.DM):
        x = x.full()
    try:
        arr = np.asarray(x, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(name, f"expected a {shape} matrix of numbers") from exc
    if arr.ndim < 2 or arr.shape[-2:] != shape:
        raise InvalidInputError(
            name, f"expected shape (..., {shape[0]}, {shape[1]}), got {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise InvalidInputError(name, "contains NaN or infinite entries")
    return arr


def head(s: Any) -> Any:
    """First three components of a 6-vector (the direction / angular part)."""
    return s[0:3] if isinstance(s, Symbolic) else s[..., 0:3]


def tail(s: Any) -> Any:
    """Last three components of a 6-vector (the moment / linear part)."""
    return s[3:6] if isinstance(s, Symbolic) else s[..., 3:6]


def cross(a: Any, b: Any) -> Any:
    """Cross product of 3-vectors (broadcast over leading axes for numpy)."""
    if is_symbolic(a, b):
        return ca.cross(a, b)
    return np.cross(a, b, axis=-1)


def dot(a: Any, b: Any) -> Any:
    """Inner product over the last axis (a scalar expression for CasADi)."""
    if is_symbolic(a, b):
        return ca.dot(a, b)
    return np.einsum("...i,...i->...", a, b)


def norm(a: Any) -> Any:
    """Euclidean norm over the last axis."""
    if is_symbolic(a):
        return ca.norm_2(a)
    return np.linalg.norm(a, axis=-1)


def sqrt(x: Any) -> Any:
    """Square root, elementwise."""
    return ca.sqrt(x) if is_symbolic(x) else np.sqrt(x)


def concat(*parts: Any) -> Any:
    """Join vectors end to end (``vertcat`` for CasADi, last axis for numpy)."""
    if is_symbolic(*parts):
        return ca.vertcat(*parts)
    parts = np.broadcast_arrays(*[np.asarray(p, dtype=float) for p in parts])
    return np.concatenate(parts, axis=-1)


def stack_rows(rows: list[Any]) -> Any:
    """Stack vectors as the rows of a matrix: ``(..., k, n)`` for numpy, ``k x n`` for CasADi."""
    if is_symbolic(*rows):
        return ca.horzcat(*rows).T
    return np.stack(np.broadcast_arrays(*rows), axis=-2)


def matvec(R: Any, v: Any) -> Any:
    """Matrix-vector product ``R v`` (batched over leading axes for numpy)."""
    if is_symbolic(R, v):
        return ca.mtimes(R, v)
    return np.einsum("...ij,...j->...i", R, v)
