"""The singularity margin: lower bounds on the model's inverse and forward margins.

Both margins are dimensionless, in ``[0, 1]``, and smooth where positive (see
``docs/singularities.md``): the inverse margin of each limb (``|n_z,i|`` for the
Tsai-Tahmasebi robot) and the forward margin of the whole robot. The relative excess of a
margin ``m`` with bound ``m_min > 0`` is ``1 - m / m_min``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from ..errors import InvalidLimitsError
from .base import Limit, Violation, label
from .nlp_rows import KnotContext, KnotRows
from .qp_rows import MarginBarriers, QPContext
from .topp_rows import StageContext, StageRows

__all__ = ["ForwardMargin", "InverseMargin", "SingularityMargin"]


@dataclass(frozen=True)
class SingularityMargin:
    """Smallest allowed distances to singularity (dimensionless, as the model's margins).

    Parameters
    ----------
    inverse
        Lower bound on every limb's inverse margin (``|n_z,i|`` for Tsai-Tahmasebi), in
        ``[0, 1)``.
    forward
        Lower bound on the forward margin, in ``[0, 1)``.
    """

    inverse: float = 0.2
    forward: float = 0.05

    def __post_init__(self) -> None:
        for name in ("inverse", "forward"):
            v = getattr(self, name)
            real = isinstance(v, (int, float, np.floating, np.integer)) and not isinstance(v, bool)
            if not real or not np.isfinite(v) or not 0 <= v < 1:
                raise InvalidLimitsError(f"margin.{name}", f"must be in [0, 1), got {v!r}")
            object.__setattr__(self, name, float(v))

    def limits(self) -> list[Limit]:
        """The :class:`Limit` objects of this margin (a zero bound imposes nothing)."""
        out: list[Limit] = []
        if self.inverse > 0:
            out.append(InverseMargin(self.inverse))
        if self.forward > 0:
            out.append(ForwardMargin(self.forward))
        return out


@dataclass(frozen=True, eq=False)
class InverseMargin(Limit):
    """Every limb's inverse margin ``m_i >= bound``."""

    bound: float
    name: ClassVar[str] = "inverse_margin"

    def labels(self, model: Any) -> tuple[str, ...]:
        return tuple(label(self.name, i) for i in range(model.n_limbs))

    def excess(self, model: Any, sample: Any) -> dict[str, np.ndarray]:
        m = sample.inverse_margins
        return {label(self.name, i): 1 - m[:, i] / self.bound for i in range(m.shape[1])}

    def pose_violations(self, model: Any, pose: Any, q: np.ndarray) -> list[Violation]:
        m = np.asarray(model.inverse_margins(pose), dtype=float).reshape(-1)
        return [
            Violation(
                label(self.name, i),
                float(1 - v / self.bound),
                f"inverse margin of limb {i} {v:.4g} below {self.bound:.4g} "
                f"({label(self.name, i)})",
            )
            for i, v in enumerate(m)
            if v < self.bound - 1e-9
        ]

    def knot_rows(self, ctx: KnotContext) -> list[KnotRows]:
        """``m_i - mu_inv >= 0`` at the free knots (``mu_inv >= bound``, a decision variable
        that the margin objective raises); tightened as a margin of :attr:`bound`."""
        m = ctx.at(ctx.inverse_margins, "free")
        expr = m - ctx.mu[0]
        labels = self.labels(ctx.model)
        return [KnotRows(self.name, labels, expr, "free", 0.0, np.inf, "margin", self.bound)]

    def stage_rows(self, ctx: StageContext) -> StageRows:
        """None: a margin is a path limit, checked along the path."""
        return StageRows.along_path()

    def qp_rows(self, ctx: QPContext) -> tuple[MarginBarriers, ...]:
        """Tier-2 linearised barriers ``G_i M u >= -gamma (m_i - bound) / dt``, one per limb."""
        k = int(ctx.model.n_limbs)
        labels = self.labels(ctx.model)
        return (MarginBarriers(labels, np.arange(k, dtype=np.int64), np.full(k, self.bound)),)


@dataclass(frozen=True, eq=False)
class ForwardMargin(Limit):
    """The forward margin ``m >= bound``."""

    bound: float
    name: ClassVar[str] = "forward_margin"

    def labels(self, model: Any) -> tuple[str, ...]:
        return (self.name,)

    def excess(self, model: Any, sample: Any) -> dict[str, np.ndarray]:
        return {self.name: 1 - np.asarray(sample.forward_margin) / self.bound}

    def pose_violations(self, model: Any, pose: Any, q: np.ndarray) -> list[Violation]:
        v = float(np.asarray(model.forward_margin(pose), dtype=float))
        if v >= self.bound - 1e-9:
            return []
        return [
            Violation(
                self.name, 1 - v / self.bound, f"forward margin {v:.4g} below {self.bound:.4g}"
            )
        ]

    def knot_rows(self, ctx: KnotContext) -> list[KnotRows]:
        """``m - mu_fwd >= 0`` at the free knots (see :meth:`InverseMargin.knot_rows`)."""
        expr = ctx.at(ctx.forward_margin, "free") - ctx.mu[1]
        return [KnotRows(self.name, (self.name,), expr, "free", 0.0, np.inf, "margin", self.bound)]

    def stage_rows(self, ctx: StageContext) -> StageRows:
        """None: a margin is a path limit, checked along the path."""
        return StageRows.along_path()

    def qp_rows(self, ctx: QPContext) -> tuple[MarginBarriers, ...]:
        """Tier-2 linearised barrier ``G_f M u >= -gamma (m_f - bound) / dt``."""
        k = int(ctx.model.n_limbs)
        index = np.array([k], dtype=np.int64)
        return (MarginBarriers((self.name,), index, np.array([self.bound])),)
