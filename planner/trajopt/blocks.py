"""The per-knot and per-interval block Functions of the NLP and their assembly helpers.

One knot's outputs (:mod:`planner.trajopt.knot_kinematics`, with the model's geometry vector
as an input) and one interval's dynamics residuals are SX Functions with their Jacobians and
weighted Hessians, generated once (per model class) and compiled to C when possible
(:mod:`planner.trajopt._compiled`);
:class:`~planner.trajopt.transcription.Transcription` maps them over a grid and assembles the
NLP's derivatives from them by the chain rule.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from screwkin.pose import exp_so3

from ._compiled import compiled
from .knot_kinematics import KnotFunction
from .layout import NLP_STATE_SIZE, STATE_PARTS

__all__ = [
    "INTERVAL_IN",
    "INTERVAL_OUT",
    "Blocks",
    "block_diagonal",
    "block_functions",
    "interval_selection",
    "used_rows",
]

_P, _R = STATE_PARTS["position"], STATE_PARTS["rotation"]
_XI, _XID = STATE_PARTS["twist"], STATE_PARTS["twist_rate"]


def _rotation_residual() -> ca.Function:
    """``vee(E - E^T)/2`` of ``E = exp(r1) exp(r0)^T exp(-delta)`` (see the module docstring)."""
    r0, r1, w0, w1, al0, al1 = (ca.SX.sym(n, 3) for n in ("r0", "r1", "w0", "w1", "al0", "al1"))
    h = ca.SX.sym("h")
    delta = h / 2 * (w0 + w1) - h**2 / 12 * (al1 - al0)
    E = ca.mtimes(ca.mtimes(exp_so3(r1), exp_so3(r0).T), exp_so3(-delta))
    res = 0.5 * ca.vertcat(E[2, 1] - E[1, 2], E[0, 2] - E[2, 0], E[1, 0] - E[0, 1])
    return ca.Function("rotation_residual", [r0, r1, w0, w1, al0, al1, h], [res])


_ROTATION_RESIDUAL = _rotation_residual()

#: Outputs of one interval: twist (6), position (3) and rotation (3) residuals, jerk term (1).
INTERVAL_OUT = 13
#: Inputs of one interval: ``y = [x_k; x_{k+1}; T_phase]``.
INTERVAL_IN = 2 * NLP_STATE_SIZE + 1


@dataclass(frozen=True)
class Blocks:
    """Per-knot and per-interval Functions and their derivatives (one knot / interval each).

    ``knot_jac_f`` is ``knot_jac`` restricted to the knot outputs the objective uses.
    """

    knot: ca.Function
    knot_jac: ca.Function
    knot_jac_f: ca.Function
    knot_hess: ca.Function
    interval: ca.Function
    interval_jac: ca.Function
    interval_hess: ca.Function
    compiled: bool


def _interval_functions() -> tuple[ca.Function, ca.Function, ca.Function]:
    """``c(y, f)`` of one interval (module docstring), its Jacobian and weighted Hessian.

    ``y = [x_k; x_{k+1}; T]`` with ``T`` the phase duration and ``f`` the interval's grid
    fraction (``h = T f``); ``c = [twist; position; rotation residuals; |a_{k+1} - a_k|^2 / h]``.
    """
    y = ca.SX.sym("y", INTERVAL_IN)
    frac = ca.SX.sym("f")
    x0, x1 = y[0:NLP_STATE_SIZE], y[NLP_STATE_SIZE : 2 * NLP_STATE_SIZE]
    h = y[2 * NLP_STATE_SIZE] * frac
    twist = x1[_XI] - x0[_XI] - h / 2 * (x0[_XID] + x1[_XID])
    position = x1[_P] - x0[_P] - h / 2 * (x0[9:12] + x1[9:12]) + h**2 / 12 * (x1[15:18] - x0[15:18])
    rotation = _ROTATION_RESIDUAL(x0[_R], x1[_R], x0[6:9], x1[6:9], x0[12:15], x1[12:15], h)
    jerk2 = ca.sum1((x1[_XID] - x0[_XID]) ** 2) / h
    c = ca.vertcat(twist, position, rotation, jerk2)
    nu = ca.SX.sym("nu", INTERVAL_OUT)
    hess = ca.cse(ca.triu(ca.hessian(ca.dot(nu, c), y)[0]))
    return (
        ca.Function("interval", [y, frac], [c], ["y", "f"], ["c"]),
        ca.Function("interval_jacobian", [y, frac], [ca.jacobian(c, y)], ["y", "f"], ["J"]),
        ca.Function("interval_hessian", [y, frac, nu], [hess], ["y", "f", "nu"], ["H"]),
    )


_INTERVAL: tuple[ca.Function, ...] = ()
_BLOCKS: dict[tuple, tuple[Any, Blocks]] = {}


def block_functions(kf: KnotFunction, f_rows: list[int], compile_: bool, label: str = "") -> Blocks:
    """The block Functions of a model's :class:`~planner.trajopt.knot_kinematics.KnotFunction`.

    With ``compile_`` they are compiled to C when possible (:mod:`planner.trajopt._compiled`;
    ``label`` names the model in the one-time notice of a compilation). The knot blocks take the
    geometry vector as their last input, so the result is cached per shared knot Function: every
    design of a model class with the
    :class:`~screwkin.manipulators.base.GeometryParameters` capability uses the same blocks.
    """
    global _INTERVAL
    key = (id(kf.stacked), tuple(f_rows), compile_)
    hit = _BLOCKS.get(key)
    if hit is not None and hit[0] is kf.stacked:
        return hit[1]
    if not _INTERVAL:
        _INTERVAL = _interval_functions()
    fns = [kf.stacked, kf.jacobian, _row_subset(kf.jacobian, f_rows), kf.hessian, *_INTERVAL]
    done = compiled(fns, label) if compile_ else None
    knot, jac, jac_f, hess, interval, interval_jac, interval_hess = done or fns
    blocks = Blocks(
        knot, jac, jac_f, hess, interval, interval_jac, interval_hess, compiled=done is not None
    )
    _BLOCKS[key] = (kf.stacked, blocks)
    return blocks


def block_diagonal(
    fn: ca.Function, args: list[Any], n: int, n_cols: int | None = None, square: bool = False
) -> Any:
    """``fn.map(n)(*args)``, the blocks ``[B_0, ..., B_{n-1}]``, as a block-diagonal matrix.

    The nonzeros of the horizontal concatenation are, column by column, those of the block
    diagonal, so this is a reinterpretation of the same nonzeros. With ``n_cols`` the matrix is
    padded with zero columns to that width (and with ``square`` with zero rows too).
    """
    block = fn.sparsity_out(0)
    rows, cols = block.size1(), block.size2()
    mapped = fn.map(n)(*args)
    diag = ca.sparsity_cast(mapped, ca.diagcat(*([block] * n)))
    if n_cols is None or n_cols == n * cols:
        return diag
    pad = n_cols - n * cols
    if square:
        return ca.diagcat(diag, ca.MX(pad, pad))
    return ca.horzcat(diag, ca.MX(n * rows, pad))


def used_rows(sparsity: ca.Sparsity, m: int) -> list[int]:
    """Rows (modulo ``m``) of the block-stacked column vector ``sparsity`` that are nonzero."""
    return sorted({int(r) % m for r in sparsity.row()})


def _row_subset(fn: ca.Function, rows: list[int]) -> ca.Function:
    """``fn`` restricted to ``rows`` of its (single) output; SX, so unused work is dropped."""
    ins = fn.sx_in()
    return ca.Function(f"{fn.name()}_rows", ins, [fn(*ins)[rows, :]], fn.name_in(), ["J"])


def interval_selection(N: int, n_phases: int, phase: np.ndarray) -> ca.DM:
    """The 0/1 matrix ``A`` with ``vec(Y) = A z``, ``Y[:, k] = [x_k; x_{k+1}; T_phase(k)]``."""
    n_z = NLP_STATE_SIZE * N + n_phases + 2
    r, c = [], []
    for k in range(N - 1):
        base = INTERVAL_IN * k
        r += list(range(base, base + 2 * NLP_STATE_SIZE))
        c += list(range(NLP_STATE_SIZE * k, NLP_STATE_SIZE * (k + 2)))
        r.append(base + 2 * NLP_STATE_SIZE)
        c.append(NLP_STATE_SIZE * N + int(phase[k]))
    sp = ca.Sparsity.triplet(INTERVAL_IN * (N - 1), n_z, r, c)
    return ca.DM(sp, 1.0)
