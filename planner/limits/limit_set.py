"""The limits of one problem on one robot, decomposed, bound and checked for support."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np

from ..errors import InvalidArgumentError, InvalidLimitsError
from .base import Formulation, Limit, Violation
from .force import Dynamics
from .margin import SingularityMargin
from .motor import MotorLimits
from .platform import PlatformBounds

__all__ = ["LimitSet"]

L = TypeVar("L", bound=Limit)


@dataclass(frozen=True)
class LimitSet:
    """Every :class:`~planner.limits.Limit` of a problem, for one model.

    Build it with :meth:`build`, which validates the public constructors' objects, binds the
    motor limits to the model's axes and, for a formulation, refuses every limit the model or
    the formulation cannot hold (:class:`~planner.errors.UnsupportedLimitError`).

    Attributes
    ----------
    model
        The robot model.
    motor
        The motor limits, bound to the model (``motor.n_axes == model.n_motors``).
    margin, bounds
        The singularity margin and platform bounds as given (``None`` when not given).
    dynamics
        The platform's mass properties and gravity for the force limits
        (:class:`~planner.limits.force.Dynamics`), or ``None``.
    items
        The limits, in a fixed order: motor, feet, margins, platform, then ``extra``.
    """

    model: Any
    motor: MotorLimits
    margin: SingularityMargin | None
    bounds: PlatformBounds | None
    items: tuple[Limit, ...]
    dynamics: Dynamics | None = None

    @classmethod
    def build(
        cls,
        model: Any,
        limits: MotorLimits,
        margin: SingularityMargin | None = None,
        bounds: PlatformBounds | None = None,
        extra: Sequence[Limit] = (),
        formulation: Formulation | None = None,
        dynamics: Dynamics | None = None,
    ) -> LimitSet:
        """Validate, decompose and bind; with ``formulation``, check every limit is supported.

        ``dynamics`` (:class:`~planner.limits.force.Dynamics`: the platform inertia, gravity,
        carriage masses) is what the force limits compute the motor forces with; a force limit
        without it is refused by every formulation, naming ``force`` and ``inertia``.

        Raises
        ------
        InvalidArgumentError
            When ``model`` has no positive integer ``n_motors``.
        InvalidLimitsError
            On objects of the wrong type or motor limits for another number of axes.
        UnsupportedLimitError
            When a limit does not apply to the model or the formulation, naming both.
        """
        n_motors = getattr(model, "n_motors", None)
        if not isinstance(n_motors, (int, np.integer)) or n_motors <= 0:
            raise InvalidArgumentError(
                "model",
                f"expected a robot model (screwkin.manipulators.base.ParallelManipulator), got "
                f"{type(model).__name__}",
            )
        if not isinstance(limits, MotorLimits):
            raise InvalidLimitsError("limits", f"expected MotorLimits, got {type(limits).__name__}")
        if margin is not None and not isinstance(margin, SingularityMargin):
            raise InvalidLimitsError(
                "margin", f"expected SingularityMargin or None, got {type(margin).__name__}"
            )
        if bounds is not None and not isinstance(bounds, PlatformBounds):
            raise InvalidLimitsError(
                "bounds", f"expected PlatformBounds or None, got {type(bounds).__name__}"
            )
        if dynamics is not None and not isinstance(dynamics, Dynamics):
            raise InvalidLimitsError(
                "dynamics",
                f"expected planner.limits.Dynamics or None, got {type(dynamics).__name__}",
            )
        for item in extra:
            if not isinstance(item, Limit):
                raise InvalidLimitsError("extra", f"expected Limit objects, got {item!r}")
        motor = limits.bind(model)
        items: list[Limit] = motor.limits(dynamics)
        if margin is not None:
            items += margin.limits()
        if bounds is not None:
            items += bounds.limits()
        items += list(extra)
        out = cls(model, motor, margin, bounds, tuple(items), dynamics)
        if formulation is not None:
            out.ensure_supported(formulation)
        return out

    def __iter__(self) -> Iterator[Limit]:
        return iter(self.items)

    def __len__(self) -> int:
        return len(self.items)

    def ensure_supported(self, formulation: Formulation) -> None:
        """Raise :class:`~planner.errors.UnsupportedLimitError` for the first limit that the
        model or ``formulation`` cannot hold."""
        for item in self.items:
            item.ensure_supported(self.model, formulation)

    def get(self, kind: type[L]) -> L | None:
        """The limit of type ``kind``, or ``None``."""
        for item in self.items:
            if isinstance(item, kind):
                return item
        return None

    def labels(self) -> tuple[str, ...]:
        """Every component label, in order."""
        return tuple(lab for item in self.items for lab in item.labels(self.model))

    def excess(self, sample: Any) -> dict[str, np.ndarray]:
        """Relative excess per label at every sample of ``sample`` (:meth:`Limit.excess`)."""
        out: dict[str, np.ndarray] = {}
        for item in self.items:
            out.update(item.excess(self.model, sample))
        return out

    def rate_order(self, label: str) -> int | None:
        """The rate order of the limit a label belongs to (``None`` for path limits)."""
        stem = label.split("[", 1)[0]
        for item in self.items:
            if stem == item.name or stem in item.labels(self.model):
                return item.rate_order
        return None

    def pose_violations(self, pose: Any) -> list[Violation]:
        """Every limit one numeric pose breaks (empty when it holds them all).

        Raises
        ------
        screwkin.errors.ScrewkinError
            When the robot cannot reach the pose (from its inverse kinematics); callers wrap
            it in their own error.
        """
        q = np.asarray(self.model.inverse_kinematics(pose), dtype=float).reshape(-1)
        return [v for item in self.items for v in item.pose_violations(self.model, pose, q)]
