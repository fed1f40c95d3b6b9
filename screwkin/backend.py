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
    "component",
    "concat",
    "cross",
    "cross3",
    "det",
    "diag",
    "dot",
    "fabs",
    "fmax",
    "head",
    "is_symbolic",
    "matvec",
    "norm",
    "scale",
    "sqrt",
    "stack_rows",
    "tail",
    "vector",
    "where",
]


def is_symbolic(*xs: Any) -> bool:
    """Return True if any argument is a CasADi ``SX`` or ``MX`` expression."""
    return any(isinstance(x, Symbolic) for x in xs)


def _refuse_complex(x: Any, name: str) -> None:
    """Raise :class:`InvalidInputError` for complex input (a float conversion would silently drop
    the imaginary part)."""
    if np.iscomplexobj(x):
        raise InvalidInputError(
            name, "complex values are not accepted; pass real numbers (take .real explicitly)"
        )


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
    _refuse_complex(x, name)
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
    _refuse_complex(x, name)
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
    return cross3(a, b)


def cross3(a: Any, b: Any) -> np.ndarray:
    """``a x b`` of numeric 3-vectors over the last axis, broadcast over the leading ones.

    The products and differences of :func:`numpy.cross` in the same order (the same bits),
    written out: several times faster on the small arrays of a pose (``np.cross`` moves axes
    and checks shapes on every call; measured 7 us against 24-45 us on one pair of 3-vectors).
    """
    a, b = np.asarray(a), np.asarray(b)
    if a.shape[-1:] != (3,) or b.shape[-1:] != (3,):
        raise InvalidInputError("a, b", f"need 3-vectors, got shapes {a.shape} and {b.shape}")
    out = np.empty(np.broadcast_shapes(a.shape, b.shape), dtype=np.result_type(a, b, 1.0))
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    out[..., 0] = a1 * b2 - a2 * b1
    out[..., 1] = a2 * b0 - a0 * b2
    out[..., 2] = a0 * b1 - a1 * b0
    return out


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
    """Join vectors end to end (``vertcat`` for CasADi, last axis for numpy).

    Numeric parts may have different lengths; their leading (batch) axes are broadcast.
    """
    if is_symbolic(*parts):
        return ca.vertcat(*parts)
    arrays = [np.asarray(p, dtype=float) for p in parts]
    batch = np.broadcast_shapes(*[a.shape[:-1] for a in arrays])
    return np.concatenate([np.broadcast_to(a, (*batch, a.shape[-1])) for a in arrays], axis=-1)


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


# -- elementwise helpers used by the robot models (numpy arrays batched, CasADi scalars) ----------


def component(x: Any, k: int) -> Any:
    """Component ``k`` of a vector: ``x[..., k]`` for numpy, ``x[k]`` for CasADi."""
    return x[k] if isinstance(x, Symbolic) else x[..., k]


def scale(s: Any, v: Any) -> Any:
    """Scalar (batch ``(...)``) times vector (``(..., n)``); plain product for CasADi."""
    if is_symbolic(s, v):
        return s * v
    return np.asarray(s)[..., None] * v


def vector(*xs: Any) -> Any:
    """Vector from scalars: ``(..., n)`` for numpy (broadcast), ``n x 1`` for CasADi."""
    if is_symbolic(*xs):
        return ca.vertcat(*xs)
    return np.stack(np.broadcast_arrays(*[np.asarray(x, dtype=float) for x in xs]), axis=-1)


def fabs(x: Any) -> Any:
    """Absolute value, elementwise."""
    return ca.fabs(x) if is_symbolic(x) else np.abs(x)


def fmax(a: Any, b: Any) -> Any:
    """Elementwise maximum."""
    return ca.fmax(a, b) if is_symbolic(a, b) else np.maximum(a, b)


def where(condition: Any, a: Any, b: Any) -> Any:
    """Elementwise ``a`` where ``condition`` holds, else ``b`` (``if_else`` for CasADi).

    Both branches are evaluated, so each must be finite everywhere (guard divisions).
    """
    if is_symbolic(condition, a, b):
        return ca.if_else(condition, a, b)
    return np.where(condition, a, b)


def diag(entries: list[Any]) -> Any:
    """Diagonal matrix from scalars: ``(..., n, n)`` for numpy (broadcast), ``n x n`` for CasADi."""
    if is_symbolic(*entries):
        return ca.diag(ca.vertcat(*entries))
    d = np.stack(np.broadcast_arrays(*[np.asarray(x, dtype=float) for x in entries]), axis=-1)
    return d[..., :, None] * np.eye(len(entries))


def det(M: Any) -> Any:
    """Determinant of a square matrix (batched ``(..., n, n)`` for numpy)."""
    return ca.det(M) if is_symbolic(M) else np.linalg.det(M)
