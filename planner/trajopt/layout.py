"""The NLP's layout: the decision variables per knot and the blocks of constraint rows.

The decision vector ``z`` holds per knot ``k`` the state ``x_k = [p; r; xi; xi_dot]``
(:data:`NLP_STATE_SIZE` numbers, parts :data:`STATE_PARTS`), then the phase durations and the
two margin levels. The constraint vector ``g`` is a sequence of :class:`RowBlock` s: the
dynamics residuals per interval, every limit's rows (:class:`~planner.limits.nlp_rows.KnotRows`)
at its knots, and the total duration. :func:`knot_context` gives the limits the symbolic
per-knot quantities they build their rows from.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from ..limits import Limit
from ..limits.force import Dynamics, ForceLimit
from ..limits.nlp_rows import KnotContext, KnotRows, collect_rows
from .knot_kinematics import OUTPUTS, knot_function

__all__ = [
    "NLP_STATE_SIZE",
    "STATE_PARTS",
    "RowBlock",
    "Rows",
    "knot_context",
    "knot_dynamics",
    "knot_sets",
    "row_specs",
]

#: Decision variables per knot: p (3), r (3), xi (6), xi_dot (6).
NLP_STATE_SIZE = 18
#: The parts of one knot's state.
STATE_PARTS = {
    "position": slice(0, 3),
    "rotation": slice(3, 6),
    "twist": slice(6, 12),
    "twist_rate": slice(12, 18),
}
_P, _XI, _XID = STATE_PARTS["position"], STATE_PARTS["twist"], STATE_PARTS["twist_rate"]
_SYM = ca.SX.sym


@dataclass(frozen=True)
class RowBlock:
    """Where one block of rows sits in ``g``.

    Attributes
    ----------
    name
        The family (a limit's stem, ``"dynamics_twist"``, ``"duration"``, ...).
    labels
        Per component its label (:class:`~planner.limits.nlp_rows.KnotRows`).
    index
        ``(occurrences, size)`` row indices into ``g`` (column-major blocks).
    knots
        Per occurrence its knot (interval rows: the interval's first knot; ``-1`` for global).
    where
        The knot set (``"interval"`` for the dynamics, ``"global"`` for the duration).
    spec
        Position of the limit block in the problem's row list, or ``-1`` for the NLP's own
        rows (dynamics, duration).
    """

    name: str
    labels: tuple[str, ...]
    index: np.ndarray
    knots: np.ndarray
    where: str
    spec: int = -1

    @property
    def equality(self) -> bool:
        """True for the NLP's own equality rows."""
        return self.spec < 0


@dataclass
class Rows:
    """Row bookkeeping of ``g``: the blocks in order."""

    count: int = 0
    blocks: list[RowBlock] = field(default_factory=list)

    def add(
        self,
        name: str,
        labels: tuple[str, ...],
        knots: np.ndarray,
        where: str,
        spec: int = -1,
    ) -> None:
        """Register a block of ``len(knots)`` occurrences of ``len(labels)`` rows."""
        n, size = len(knots), len(labels)
        idx = self.count + np.arange(n * size).reshape(n, size)
        self.count += n * size
        self.blocks.append(RowBlock(name, labels, idx, np.asarray(knots, dtype=int), where, spec))

    def limit_blocks(self) -> list[RowBlock]:
        """The limits' blocks, in the order of the problem's row list."""
        return [b for b in self.blocks if b.spec >= 0]


def knot_sets(n_knots: int, phase_knots: tuple[int, ...]) -> dict[str, np.ndarray]:
    """The knot sets of :data:`planner.limits.nlp_rows.KnotSet` for one grid."""
    fixed = set(phase_knots)
    return {
        "free": np.array([k for k in range(n_knots) if k not in fixed], dtype=int),
        "moving": np.arange(1, n_knots - 1),
        "every": np.arange(n_knots),
        "interval": np.arange(n_knots - 1),
    }


def knot_context(
    model: Any, sizes: tuple[int, ...], n_knots: int, phase_knots: tuple[int, ...], **given: Any
) -> KnotContext:
    """A :class:`~planner.limits.nlp_rows.KnotContext` of ``n_knots`` knots.

    ``given`` holds the symbols of the transcription (``O``, ``Z``, ``h``, ``mu``); without
    them fresh symbols are made (a probe context: the limits' row specifications and their
    structural signature, without a transcription).
    """
    N = n_knots
    O = given.get("O", _SYM("O", sum(sizes), N))
    Z = given.get("Z", _SYM("Z", NLP_STATE_SIZE, N))
    h = given.get("h", _SYM("h", 1, N - 1))
    mu = given.get("mu", _SYM("mu", 2))
    off = np.cumsum([0, *sizes])
    parts = {name: O[int(off[i]) : int(off[i + 1]), :] for i, name in enumerate(OUTPUTS)}
    return KnotContext(
        model=model,
        n_knots=N,
        knots=knot_sets(N, phase_knots),
        position=Z[_P, :],
        twist=Z[_XI, :],
        twist_rate=Z[_XID, :],
        h=h,
        mu=mu,
        **parts,
    )


def knot_dynamics(limits: Sequence[Limit]) -> Dynamics | None:
    """The :class:`~planner.limits.force.Dynamics` the knot function needs for the force
    limits among ``limits`` (``None`` without them: the knot function has no force output)."""
    return next(
        (i.dynamics for i in limits if isinstance(i, ForceLimit) and i.dynamics is not None), None
    )


def row_specs(model: Any, limits: Sequence[Limit], phase_knots: int = 1) -> list[KnotRows]:
    """The limits' row blocks on a probe grid: their bounds, rules and signature."""
    kf = knot_function(model, knot_dynamics(limits))
    n_ph = max(int(phase_knots), 1)
    n = 2 * n_ph + 1
    ctx = knot_context(model, kf.sizes, n, tuple(range(0, n, 2)))
    return collect_rows(limits, ctx)
