"""The limit contract: one object per limit, lowered once into every formulation.

A *limit* is one physical restriction of the robot or its task (a motor's speed, a foot's travel
region, the forward singularity margin, the platform's height, ...). The public constructors
(:class:`~planner.limits.MotorLimits`, :class:`~planner.limits.SingularityMargin`,
:class:`~planner.limits.PlatformBounds`) hold the user's numbers; :meth:`LimitSet.build`
decomposes them into :class:`Limit` objects, each of which knows, in one place,

* its **labels**: one per component, ``name[index]`` (``"velocity[2]"``, ``"foot_region[0]"``,
  ``"forward_margin"``), the names the planner, the controller, the reports and the scenario
  messages all use (:func:`label`);
* its **excess** on a sampled trajectory (the between-knot checker): a relative excess per
  label and sample, ``<= 0`` where the limit holds (:meth:`Limit.excess`);
* its **fixed-pose check** (start, goal, waypoints, path poses) as :class:`Violation` records;
* its **rate order** ``r``: a uniform time stretch ``t -> k t`` divides the limited quantity by
  ``k^r`` (1 for velocities, 2 for accelerations, 3 for jerks; ``None`` for path limits, which
  a time stretch does not change);
* its **lowerings** into the three formulations: NLP knot rows of the free-path planner
  (:meth:`Limit.knot_rows`), stage rows of the fixed-path timing (:meth:`Limit.stage_rows`) and
  QP rows of the resolved-rate controller (:meth:`Limit.qp_rows`). A limit that has no lowering
  for a formulation is refused there at construction, by name (:meth:`Limit.unsupported`).

What a limit needs of the robot is stated by the capability protocols of
:mod:`screwkin.manipulators.base` it lists in :attr:`Limit.requires`; a model without them gets
an :class:`~planner.errors.UnsupportedLimitError` naming the limit and the model, never a limit
applied to the wrong quantities.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any, ClassVar, Literal

import numpy as np

from ..errors import UnsupportedLimitError

__all__ = ["FORMULATIONS", "Formulation", "Limit", "Violation", "label", "model_name"]

#: The formulations a limit is lowered into.
Formulation = Literal["plan", "topp", "control"]
FORMULATIONS: tuple[Formulation, ...] = ("plan", "topp", "control")

_LOWERING = {"plan": "knot_rows", "topp": "stage_rows", "control": "qp_rows"}
_WHAT = {
    "plan": "the free-path planner (plan_trajectory)",
    "topp": "fixed-path timing (time_optimal_along_path)",
    "control": "the resolved-rate controller",
}


def label(name: str, index: int | None = None) -> str:
    """The label of one limit component: ``name`` or ``name[index]``."""
    return name if index is None else f"{name}[{index}]"


def model_name(model: Any) -> str:
    """A short name of a robot model for messages (its class name)."""
    return type(model).__name__


@dataclass(frozen=True)
class Violation:
    """One broken limit: which component, by how much, and where.

    Attributes
    ----------
    label
        The component's label (:func:`label`), e.g. ``"travel[3]"``.
    excess
        Relative excess in the limit's own normalisation (see :meth:`Limit.excess`); ``> 0``.
    message
        What is broken, with the value and the bound in SI units.
    where
        Where along the motion (``"start"``, ``"t = 0.31 s"``, ``"s = 0.42"``) or ``""``.
    """

    label: str
    excess: float
    message: str
    where: str = ""

    def __str__(self) -> str:
        return f"{self.message} at {self.where}" if self.where else self.message


class Limit(ABC):
    """One limit, as every formulation sees it (module docstring).

    Subclasses set :attr:`name`, :attr:`rate_order` and :attr:`requires`, implement
    :meth:`labels` and :meth:`excess`, and override the lowerings they support.

    Attributes
    ----------
    name
        The family name, the stem of every label.
    rate_order
        Power of the time-stretch factor that divides the limited quantity, or ``None``.
    requires
        Capability protocols (:mod:`screwkin.manipulators.base`) the model must satisfy.
    """

    name: ClassVar[str]
    rate_order: ClassVar[int | None] = None
    requires: ClassVar[tuple[type, ...]] = ()

    # -- what the limit is ------------------------------------------------------------------------

    @abstractmethod
    def labels(self, model: Any) -> tuple[str, ...]:
        """The labels of the limit's components on ``model``."""

    @abstractmethod
    def excess(self, model: Any, sample: Any) -> dict[str, np.ndarray]:
        """Relative excess per label at every sample (``<= 0`` where the limit holds).

        ``sample`` is a :class:`~planner.trajectory.TrajectorySample` of ``model``. The
        normalisation is the limit's own: rate limits and margins are ratios to their bound
        (``|v| / v_max - 1``, ``1 - m / m_min``), lengths are in units of 1 mm (or of a
        stated scale), so a checker tolerance of ``1e-3`` means 0.1 % of a rate or 1 um.
        """

    def pose_violations(self, model: Any, pose: Any, q: np.ndarray) -> list[Violation]:
        """What the limit says of one fixed numeric pose with motor coordinates ``q``.

        Rate limits say nothing of a pose (the default).
        """
        return []

    # -- where it applies -------------------------------------------------------------------------

    def unsupported(self, model: Any, formulation: Formulation) -> str | None:
        """Why this limit cannot be used with ``model`` in ``formulation``, or ``None``."""
        missing = [p.__name__ for p in self.requires if not isinstance(model, p)]
        if missing:
            return (
                f"{self.name} needs a robot with {', '.join(missing)}; {model_name(model)} "
                "has none: remove the limit or use a model that provides it"
            )
        method = _LOWERING[formulation]
        if getattr(type(self), method) is getattr(Limit, method):
            return f"{self.name} is not supported by {_WHAT[formulation]}"
        return None

    def ensure_supported(self, model: Any, formulation: Formulation) -> None:
        """Raise :class:`~planner.errors.UnsupportedLimitError` if :meth:`unsupported` says so."""
        reason = self.unsupported(model, formulation)
        if reason is not None:
            raise UnsupportedLimitError(self.name, model_name(model), formulation, reason)

    # -- lowerings (overridden by the limits that support a formulation) --------------------------

    def knot_rows(self, ctx: Any) -> Iterable[Any]:
        """NLP rows at the knots of the free-path planner (:mod:`planner.trajopt`)."""
        raise UnsupportedLimitError(self.name, "", "plan", _WHAT["plan"])

    def stage_rows(self, ctx: Any) -> Any:
        """Stage rows of the fixed-path timing (:mod:`planner.topp`)."""
        raise UnsupportedLimitError(self.name, "", "topp", _WHAT["topp"])

    def qp_rows(self, ctx: Any) -> Any:
        """Rows of the resolved-rate controller's QP (:mod:`planner.control`)."""
        raise UnsupportedLimitError(self.name, "", "control", _WHAT["control"])
