"""Assembly of the parallel-manipulator Jacobians (eq. 7) and the velocity maps.

Stacking eq. (6) of every limb gives

.. math:: J_x \\dot x = J_q \\dot q, \\qquad
          J_x = \\begin{bmatrix} J_{x,1} \\\\ \\vdots \\\\ J_{x,m} \\end{bmatrix}, \\quad
          J_q = \\mathrm{blockdiag}(J_{q,1}, \\dots, J_{q,m}),

with ``xdot = [omega; v]`` about the reference point the limbs' screws are written about.
Lower-mobility limbs add constraint wrenches ``W`` (screws reciprocal to every joint of a limb):
every feasible platform twist satisfies ``swap_halves(W) xdot = 0`` (:func:`constraint_matrix`).

The velocity maps invert ``J_q`` or ``J_x`` and refuse to do so near a singularity: they raise
:class:`~screwkin.errors.SingularConfigurationError` when the 2-norm condition number exceeds
``max_condition`` (default :data:`MAX_CONDITION`). ``J_x`` mixes units (its first three columns
are moments, in metres, the last three are dimensionless), so its condition number is taken after
dividing the first three columns by a characteristic length (default: the largest norm of a row's
first three entries divided by the largest norm of a row's last three, i.e. the farthest
reciprocal-screw axis from the reference point).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from .backend import as_matrix, as_vector, is_symbolic
from .errors import InvalidInputError, SingularConfigurationError
from .limb import Limb
from .screw import swap_halves

__all__ = [
    "MAX_CONDITION",
    "ParallelJacobians",
    "assemble",
    "constraint_matrix",
    "jacobian_condition",
    "motor_rates",
    "parallel_jacobians",
    "platform_twist",
]

#: Default largest condition number a velocity map accepts before refusing to invert.
MAX_CONDITION = 1e8


@dataclass(frozen=True)
class ParallelJacobians:
    """Everything :func:`assemble` computes from a list of limbs.

    Attributes
    ----------
    Jx
        ``(n, 6)`` stacked ``J_x,i`` (eq. 7).
    Jq
        ``(n, n)`` block-diagonal ``J_q`` (diagonal when every ``J_q,i`` is).
    constraints
        ``(c, 6)`` stacked constraint wrenches of all limbs (rows; ``(0, 6)`` for six-joint limbs).
    rows_of_limb
        For each limb, the slice of rows of ``Jx``/``Jq`` that belong to it.
    """

    Jx: Any
    Jq: Any
    constraints: Any
    rows_of_limb: tuple[slice, ...]


def _check_limbs(limbs: Sequence[Limb]) -> list[Limb]:
    limbs = list(limbs)
    if not limbs:
        raise InvalidInputError("limbs", "give at least one Limb")
    for k, lb in enumerate(limbs):
        if not isinstance(lb, Limb):
            raise InvalidInputError(f"limbs[{k}]", f"expected a Limb, got {type(lb).__name__}")
    return limbs


def _blockdiag(blocks: list[Any], symbolic: bool) -> Any:
    if symbolic:
        return ca.diagcat(*[ca.SX(b) if isinstance(b, np.ndarray) else b for b in blocks])
    n = sum(b.shape[0] for b in blocks)
    out = np.zeros((n, n))
    i = 0
    for b in blocks:
        k = b.shape[0]
        out[i : i + k, i : i + k] = b
        i += k
    return out


def parallel_jacobians(limbs: Sequence[Limb]) -> tuple[Any, Any]:
    """``(J_x, J_q)`` of eq. (7) from the limbs' :meth:`~screwkin.limb.Limb.jacobian_rows`.

    Parameters
    ----------
    limbs
        The limbs, in the order of the motor coordinates; their screws must share one reference
        point and frame.

    Returns
    -------
    Jx
        ``(n, 6)`` numpy array or CasADi ``SX`` (if any limb is symbolic).
    Jq
        ``(n, n)`` block diagonal.
    """
    pj = assemble(limbs, constraints=False)
    return pj.Jx, pj.Jq


def assemble(limbs: Sequence[Limb], constraints: bool = True) -> ParallelJacobians:
    """:func:`parallel_jacobians` plus the stacked constraint wrenches and row bookkeeping."""
    limbs = _check_limbs(limbs)
    symbolic = any(lb.is_symbolic for lb in limbs)
    rows = [lb.jacobian_rows() for lb in limbs]
    slices, i = [], 0
    for Jx_i, _ in rows:
        slices.append(slice(i, i + Jx_i.shape[0]))
        i += Jx_i.shape[0]
    Jx: Any
    if symbolic:
        Jx = ca.vertcat(*[ca.SX(r[0]) if isinstance(r[0], np.ndarray) else r[0] for r in rows])
    else:
        Jx = np.vstack([r[0] for r in rows])
    Jq = _blockdiag([r[1] for r in rows], symbolic)
    W = constraint_matrix(limbs, swap=False) if constraints else None
    return ParallelJacobians(Jx, Jq, W, tuple(slices))


def constraint_matrix(limbs: Sequence[Limb], swap: bool = True) -> Any:
    """All limbs' constraint wrenches stacked.

    With ``swap=True`` (default) the rows are ``swap_halves(w)``, so every feasible platform
    twist satisfies ``constraint_matrix(limbs) @ xdot = 0``; with ``swap=False`` the wrenches
    themselves. ``(c, 6)``; ``(0, 6)`` when every limb has six independent joints.
    """
    limbs = _check_limbs(limbs)
    blocks = [lb.constraint_wrenches() for lb in limbs]
    if any(lb.is_symbolic for lb in limbs):
        Ws = ca.vertcat(*[ca.SX(w) if isinstance(w, np.ndarray) else w for w in blocks])
        return swap_halves(Ws) if swap and Ws.shape[0] else Ws
    W = np.vstack(blocks).reshape(-1, 6)
    return swap_halves(W) if swap else W


def jacobian_condition(M: Any, which: str = "Jq", length: float | None = None) -> float:
    """2-norm condition number of ``Jq``, or of ``Jx`` with its moment columns scaled.

    For ``which="Jx"`` the first three columns are divided by ``length`` (metres; default as in
    the module docstring). ``inf`` for a singular or non-square matrix.

    Raises
    ------
    InvalidInputError
        If ``M`` is not numbers or has NaN or infinite entries (argument named by ``which``).
    """
    try:
        M = np.asarray(M, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(which, "expected a matrix of numbers") from exc
    if not np.all(np.isfinite(M)):
        raise InvalidInputError(which, "contains NaN or infinite entries")
    if M.ndim != 2 or M.shape[0] != M.shape[1] or M.size == 0:
        return float("inf")
    if which == "Jx" and M.shape[1] == 6:
        if length is None:
            top = np.max(np.linalg.norm(M[:, :3], axis=1))
            bottom = np.max(np.linalg.norm(M[:, 3:], axis=1))
            length = top / bottom if top > 0 and bottom > 0 else 1.0
        M = M.copy()
        M[:, :3] /= length
    sv = np.linalg.svd(M, compute_uv=False)
    return float("inf") if sv[-1] <= 0 else float(sv[0] / sv[-1])


def _matrix(M: Any, name: str, rows: int | None, cols: int | None, what: str) -> np.ndarray:
    """``M`` as a finite 2-D float array with the given row / column counts (None: any)."""
    if isinstance(M, ca.DM):
        M = M.full()
    try:
        arr = np.asarray(M, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(name, "expected a matrix of numbers") from exc
    if (
        arr.ndim != 2
        or (rows is not None and arr.shape[0] != rows)
        or (cols is not None and arr.shape[1] != cols)
    ):
        raise InvalidInputError(name, f"expected {what}, got shape {arr.shape}")
    return as_matrix(arr, arr.shape, name)


def _solve(
    A: np.ndarray, b: np.ndarray, which: str, max_condition: float, length: float | None
) -> np.ndarray:
    """``A^-1 b`` (``b`` rows batched) for validated ``A`` and ``b``, refusing near-singular A."""
    cond = jacobian_condition(A, which, length)
    if not cond <= max_condition:
        raise SingularConfigurationError(which, cond)
    return np.linalg.solve(A, b[..., None])[..., 0] if b.ndim > 1 else np.linalg.solve(A, b)


def motor_rates(Jx: Any, Jq: Any, twist: Any, max_condition: float = MAX_CONDITION) -> Any:
    """Motor velocities ``qdot = J_q^-1 J_x xdot`` (inverse velocity map).

    Parameters
    ----------
    Jx, Jq
        From :func:`parallel_jacobians`, ``(n, 6)`` and ``(n, n)``.
    twist
        Platform twist ``[omega; v_P]``, ``(6,)`` or a batch ``(N, 6)`` (rad/s, m/s).
    max_condition
        Largest accepted condition number of ``J_q``.

    Raises
    ------
    SingularConfigurationError
        If ``J_q`` is singular or its condition number exceeds ``max_condition``.
    """
    if is_symbolic(Jx, Jq, twist):
        return ca.solve(Jq, ca.mtimes(Jx, twist))
    tw = as_vector(twist, 6, "twist")
    Jx = _matrix(Jx, "Jx", None, 6, "an (n, 6) matrix")
    n = Jx.shape[0]
    Jq = _matrix(Jq, "Jq", n, n, f"a square ({n}, {n}) matrix, one row per row of Jx")
    return _solve(Jq, tw @ Jx.T, "Jq", max_condition, None)


def platform_twist(
    Jx: Any, Jq: Any, qdot: Any, max_condition: float = MAX_CONDITION, length: float | None = None
) -> Any:
    """Platform twist ``xdot = J_x^-1 J_q qdot`` (forward velocity map, square ``J_x`` only).

    Parameters
    ----------
    Jx
        ``(6, 6)`` Jacobian (rows: the limbs' reciprocal screws with halves swapped).
    Jq
        ``(6, m)``: ``J_q`` (``m = 6``), or ``[J_q; 0]`` with zero rows for added constraint rows.
    qdot
        Motor rates, ``(m,)`` or a batch ``(N, m)``.
    max_condition, length
        Largest accepted condition number of ``J_x`` with its moment columns over ``length``
        (metres; default as in the module docstring).

    Raises
    ------
    SingularConfigurationError
        If ``J_x`` (moment columns scaled by ``length``) is singular or its condition number
        exceeds ``max_condition``.
    InvalidInputError
        If ``J_x`` is not 6 x 6 (a lower-mobility robot: add its constraint rows first), ``J_q``
        is not ``(6, m)``, ``qdot`` is not ``(..., m)``, or any of them has NaN or infinite
        entries.
    """
    if is_symbolic(Jx, Jq, qdot):
        return ca.solve(Jx, ca.mtimes(Jq, qdot))
    Jx = _matrix(
        Jx, "Jx", 6, 6, "a (6, 6) matrix (a lower-mobility robot: add its constraint rows first)"
    )
    Jq = _matrix(Jq, "Jq", 6, None, "a (6, m) matrix, one row per row of Jx")
    qd = np.asarray(qdot, dtype=float)
    if qd.ndim == 0 or qd.shape[-1:] != (Jq.shape[1],) or not np.all(np.isfinite(qd)):
        raise InvalidInputError(
            "qdot", f"expected finite motor rates of length {Jq.shape[1]}, got shape {qd.shape}"
        )
    return _solve(Jx, qd @ Jq.T, "Jx", max_condition, length)
