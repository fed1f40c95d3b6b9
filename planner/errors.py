"""Exceptions raised by :mod:`planner`.

Every error the planner raises on purpose derives from :class:`PlannerError`; kinematic errors
from :mod:`screwkin` pass through unchanged (they already say which limb or input is at fault).
"""

from __future__ import annotations

from collections.abc import Sequence


class PlannerError(Exception):
    """Base class of every error raised on purpose by :mod:`planner`."""


class InvalidLimitsError(PlannerError, ValueError):
    """Motor limits, margins or bounds that are negative, inconsistent or of the wrong shape.

    Parameters
    ----------
    name
        The offending field (e.g. ``"velocity"`` or ``"lower/upper"``).
    message
        What was wrong and what is expected.
    """

    def __init__(self, name: str, message: str) -> None:
        self.name = name
        super().__init__(f"{name}: {message}")


class InvalidArgumentError(PlannerError, ValueError):
    """An argument of a planner function or constructor has the wrong type, shape or value.

    Parameters
    ----------
    name
        The offending argument (e.g. ``"knots"`` or ``"options.check_rate"``).
    message
        What was wrong and what is expected.
    """

    def __init__(self, name: str, message: str) -> None:
        self.name = name
        super().__init__(f"{name}: {message}")


class UnsupportedLimitError(PlannerError, ValueError):
    """A limit that the robot model or the formulation cannot hold.

    Raised at construction (``plan_trajectory``, ``time_optimal_along_path``,
    ``ResolvedRateController``, scenario loading), never silently ignored or applied to other
    quantities.

    Parameters
    ----------
    limit
        The limit's family name (e.g. ``"foot_speed"``).
    model
        The model's name (``""`` when not known where raised).
    formulation
        ``"plan"``, ``"topp"`` or ``"control"``.
    reason
        Why, and what to do.
    """

    def __init__(self, limit: str, model: str, formulation: str, reason: str) -> None:
        self.limit = limit
        self.model = model
        self.formulation = formulation
        super().__init__(f"{limit}: {reason}")


class LimitViolationError(PlannerError):
    """A given state (e.g. the start pose) already breaks a limit or the singularity margin.

    Parameters
    ----------
    what
        Which state (``"start"``, ``"goal"``, ``"path at s = 0.4"``).
    violations
        Each broken limit: :class:`~planner.limits.Violation` records or plain descriptions,
        with values and bounds. ``violations`` keeps their texts, ``records`` the records.
    """

    def __init__(self, what: str, violations: Sequence[object]) -> None:
        self.records = [v for v in violations if not isinstance(v, str)]
        self.violations = [str(v) for v in violations]
        detail = "; ".join(self.violations)
        super().__init__(f"{what} breaks its limits: {detail}")


class InfeasibleProblemError(PlannerError):
    """The optimiser found no solution that holds every constraint.

    Parameters
    ----------
    status
        The solver's return status (e.g. IPOPT's ``"Infeasible_Problem_Detected"``).
    active_constraints
        Names of the constraints that bind or are violated at the last iterate, most violated
        first.
    message
        Optional extra explanation.
    """

    def __init__(
        self, status: str, active_constraints: Sequence[str], message: str | None = None
    ) -> None:
        self.status = status
        self.active_constraints = list(active_constraints)
        binding = ", ".join(self.active_constraints[:8]) or "none identified"
        text = message or "no trajectory holds every limit"
        super().__init__(
            f"{text} (solver status {status!r}; binding constraints: {binding}). Relax the limits "
            f"or the margin, move the goal, or add knots."
        )


class ScenarioError(PlannerError, ValueError):
    """A scenario file is missing, unreadable, or has a bad value.

    Parameters
    ----------
    path
        The scenario file.
    key
        Dotted key of the offending entry (``""`` for the whole file).
    message
        What was expected.
    """

    def __init__(self, path: str, key: str, message: str) -> None:
        self.path = str(path)
        self.key = key
        where = f"{self.path}: {key}" if key else self.path
        super().__init__(f"{where}: {message}")


class InvalidStateError(PlannerError, ValueError):
    """A measured state given to the controller or simulator is malformed (shape, NaN, type).

    Parameters
    ----------
    name
        The offending argument (e.g. ``"q"`` or ``"pose"``).
    message
        What was wrong and what is expected.
    """

    def __init__(self, name: str, message: str) -> None:
        self.name = name
        super().__init__(f"{name}: {message}")
