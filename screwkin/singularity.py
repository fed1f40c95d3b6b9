"""Basis-free measures of closeness to singularity: the pencil margin and numerical nullity.

A limb whose unactuated joints leave a *pencil* of reciprocal lines (a two-system, e.g. the
revolute-spherical dyad) contributes two rows to ``J_x``, but which two lines of the pencil are
chosen is arbitrary. :func:`pencil_margin` measures how far the stacked rows are from linear
dependence in a way that does not depend on that choice (a limb may contribute any number of
rows; a one-row block gives the row's norm, as in the Gough-Stewart margin):

.. math::

    m = \\frac{|\\det M|}{\\prod_i \\sqrt{\\det(M_i M_i^T)}}, \\qquad
    M = \\begin{bmatrix} M_1 \\\\ \\vdots \\\\ M_k \\end{bmatrix},

with ``M_i`` the block of rows of limb ``i``. Replacing ``M_i`` by ``T_i M_i`` (any invertible
``T_i``) multiplies numerator and denominator by ``|det T_i|``, so ``m`` is unchanged, and by
Fischer's inequality ``0 <= m <= 1``, with ``m = 1`` when the blocks span mutually orthogonal
subspaces and ``m = 0`` exactly when ``M`` is singular. A degenerate block (rows of one limb
linearly dependent, so ``det(M_i M_i^T) = 0``) makes ``M`` singular, and the margin is then 0.

:func:`nullity` counts the singular values of a row-normalised matrix below a tolerance (rows that
are numerically zero stay zero). It is the basis-free count used for ``jq_nullity`` and
``jx_nullity``.

Both work on numpy arrays (batched over leading axes) or CasADi expressions (pencil margin).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from .backend import det, dot, fabs, fmax, is_symbolic, norm, sqrt, stack_rows, vector, where
from .errors import InvalidInputError

__all__ = [
    "NULLITY_TOLERANCE",
    "SingularityKind",
    "SingularityReport",
    "classify",
    "classify_nullities",
    "nullity",
    "pencil_margin",
    "pencil_normaliser",
    "report",
    "singular_values",
]

SingularityKind = Literal["regular", "inverse", "forward", "combined"]


@dataclass(frozen=True)
class SingularityReport:
    """Distance to singularity of one pose.

    Attributes
    ----------
    inverse_margin
        Dimensionless distance to an inverse (actuator, ``J_q`` singular) singularity, in
        ``[0, 1]``: the smallest of ``inverse_margins``.
    forward_margin
        Dimensionless distance to a forward (direct, ``J_x`` singular) singularity, in ``[0, 1]``.
    kind
        ``"regular"``, ``"inverse"``, ``"forward"`` or ``"combined"`` (both at once), from the
        same singular values as the nullities: inverse when ``jq_nullity > 0``, forward when
        ``jx_nullity > 0`` (:func:`classify_nullities`), so ``kind`` and the nullities never
        disagree. The margins are smooth distances on another scale (a product of singular-value
        ratios, not the smallest one): away from singularities both say "regular", at one both
        are zero, but within a factor of order one of ``tolerance`` a margin may lie on the other
        side of ``tolerance`` than the smallest singular value (:func:`classify` judges from the
        margins alone).
    jq_nullity
        Number of independent motor velocities that leave the platform still.
    jx_nullity
        Number of independent platform twists the limbs allow with every motor locked.
    inverse_margins
        Per-limb inverse margins, ``(n_limbs,)``; each is smooth where positive.
    tolerance
        Threshold used for ``kind`` and the nullities.
    """

    inverse_margin: float
    forward_margin: float
    kind: SingularityKind
    jq_nullity: int
    jx_nullity: int
    inverse_margins: np.ndarray
    tolerance: float


#: Default threshold on the singular values of a row-normalised matrix.
NULLITY_TOLERANCE = 1e-8


def pencil_margin(blocks: Sequence[Sequence[Any]]) -> Any:
    """Basis-free forward margin of stacked row blocks, in ``[0, 1]``.

    Parameters
    ----------
    blocks
        One block of rows per limb, e.g. a pair ``(r_a, r_b)`` for a pencil or ``(r,)`` for a
        one-system; each row is ``(..., n)`` numeric (batched) or an ``n x 1`` CasADi column, and
        the total number of rows must equal ``n`` (square ``M``).

    Returns
    -------
    numpy.ndarray or casadi.SX
        ``|det M| / prod_i sqrt(det(M_i M_i^T))`` (:func:`pencil_normaliser`); shape ``(...)`` or
        a scalar expression. It is 0 where a block is degenerate (normaliser 0: ``M`` is then
        singular), never NaN.

    Raises
    ------
    InvalidInputError
        If a block is empty or the rows do not make a square matrix.
    """
    rows = _rows_of(blocks)
    n = rows[0].shape[0] if is_symbolic(*rows) else np.shape(rows[0])[-1]
    if len(rows) != n:
        raise InvalidInputError("blocks", f"{len(rows)} rows of length {n} do not make M square")
    denominator = pencil_normaliser(blocks)
    positive = denominator > 0
    m = where(positive, fabs(det(stack_rows(rows))) / where(positive, denominator, 1.0), 0.0)
    return m if is_symbolic(m) else np.asarray(m)[()]


def _rows_of(blocks: Sequence[Sequence[Any]]) -> list[Any]:
    blocks = list(blocks)
    if not blocks or any(len(block) == 0 for block in blocks):
        raise InvalidInputError("blocks", "give one non-empty block of rows per limb")
    return [r for block in blocks for r in block]


def pencil_normaliser(blocks: Sequence[Sequence[Any]]) -> Any:
    """Denominator of :func:`pencil_margin`: ``prod_i sqrt(det(M_i M_i^T))`` of the blocks.

    For a one-row block the factor is the row's norm ``|r|``, for a two-row block
    ``sqrt(|r_a|^2 |r_b|^2 - (r_a . r_b)^2)``; a Gram determinant that rounds below zero (a
    degenerate block) counts as zero. Models that evaluate ``|det M|`` in a cheaper closed form
    divide it by this (guarding a zero, as :func:`pencil_margin` does).
    """
    _rows_of(blocks)
    denominator = 1.0
    for block in blocks:
        denominator = denominator * _block_volume(list(block))
    return denominator


def _block_volume(block: list[Any]) -> Any:
    """``sqrt(det(B B^T))`` of the rows ``block``: the volume they span."""
    if len(block) == 1:
        return norm(block[0])
    if len(block) == 2:
        ra, rb = block
        gaa, gbb, gab = dot(ra, ra), dot(rb, rb), dot(ra, rb)
        return sqrt(fmax(gaa * gbb - gab * gab, 0.0))
    gram = stack_rows([vector(*[dot(ra, rb) for rb in block]) for ra in block])
    return sqrt(fmax(det(gram), 0.0))


def singular_values(matrix: np.ndarray, zero_row: float = NULLITY_TOLERANCE) -> np.ndarray:
    """Singular values of ``matrix`` after scaling each row to unit length, largest first.

    Row scaling does not change the null space; it makes the threshold of :func:`nullity`
    independent of the units and lengths of the rows. A row whose norm is at most ``zero_row``
    is set to zero instead of scaled: such a row (e.g. ``[d_x, d_y] / L`` of a vertical limb) is
    made of rounding errors, and scaling it up would turn noise into a spurious independent row.
    So rows should be of order one where they do not degenerate. Numeric, batched ``(..., r, c)``.
    """
    M = np.asarray(matrix, dtype=float)
    norms = np.linalg.norm(M, axis=-1, keepdims=True)
    M = np.where(norms > zero_row, M / np.where(norms > zero_row, norms, 1.0), 0.0)
    return np.linalg.svd(M, compute_uv=False)


def nullity(matrix: np.ndarray, tolerance: float = NULLITY_TOLERANCE) -> np.ndarray | int:
    """Number of independent vectors ``x`` with ``matrix @ x ~ 0``.

    Counts the singular values of the row-normalised matrix (:func:`singular_values`, rows of
    norm at most ``tolerance`` counting as zero) that are at most ``tolerance``, plus
    ``columns - rows`` when the matrix is wide. Numeric only; batched over leading axes.
    """
    M = np.asarray(matrix, dtype=float)
    sv = singular_values(M, tolerance)
    count = np.sum(sv <= tolerance, axis=-1) + max(M.shape[-1] - M.shape[-2], 0)
    return int(count) if np.ndim(count) == 0 else count


def classify(inverse_margin: float, forward_margin: float, tolerance: float) -> SingularityKind:
    """Kind of a pose from its margins: each margin at most ``tolerance`` counts as singular."""
    inverse = inverse_margin <= tolerance
    forward = forward_margin <= tolerance
    if inverse and forward:
        return "combined"
    if inverse:
        return "inverse"
    return "forward" if forward else "regular"


def classify_nullities(jq_nullity: int, jx_nullity: int) -> SingularityKind:
    """Kind of a pose from its nullities: inverse when ``jq_nullity > 0``, forward when
    ``jx_nullity > 0`` (the kind :func:`report` gives)."""
    inverse, forward = jq_nullity > 0, jx_nullity > 0
    if inverse and forward:
        return "combined"
    if inverse:
        return "inverse"
    return "forward" if forward else "regular"


def report(
    inverse_margins: np.ndarray,
    forward_margin: float,
    phi_x: np.ndarray,
    phi_q: np.ndarray,
    tolerance: float = NULLITY_TOLERANCE,
) -> SingularityReport:
    """Assemble a :class:`SingularityReport` from the margins and the loop-closure Jacobians.

    Parameters
    ----------
    inverse_margins
        Per-limb inverse margins, ``(n_limbs,)``.
    forward_margin
        Forward margin.
    phi_x, phi_q
        Basis-free derivatives of the loop-closure equations w.r.t. the (scaled) platform twist
        and the motor coordinates; ``jx_nullity = nullity(phi_x)`` (motors locked) and
        ``jq_nullity = nullity(phi_q)`` (platform held).
    tolerance
        Threshold of :func:`nullity` (``kind`` follows the nullities).
    """
    inv = np.asarray(inverse_margins, dtype=float)
    fwd = float(forward_margin)
    jq, jx = int(nullity(phi_q, tolerance)), int(nullity(phi_x, tolerance))
    return SingularityReport(
        inverse_margin=float(inv.min()),
        forward_margin=fwd,
        kind=classify_nullities(jq, jx),
        jq_nullity=jq,
        jx_nullity=jx,
        inverse_margins=inv,
        tolerance=tolerance,
    )
