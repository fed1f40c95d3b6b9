"""Exceptions raised by :mod:`screwkin`.

Every error the package raises on purpose derives from :class:`ScrewkinError`, so a caller can
catch the whole family at once. Each exception carries the data that explain it as attributes,
and its message says what was wrong and what to do about it.
"""

from __future__ import annotations

__all__ = [
    "DegenerateGeometryError",
    "ForwardKinematicsError",
    "InvalidInputError",
    "NoReciprocalScrewError",
    "RankDeficientError",
    "ScrewkinError",
    "SingularConfigurationError",
    "UnreachablePoseError",
]


class ScrewkinError(Exception):
    """Base class of every error raised on purpose by :mod:`screwkin`."""


class InvalidInputError(ScrewkinError, ValueError):
    """An argument has the wrong shape, type or value (NaN, infinite, out of range).

    Parameters
    ----------
    name
        Name of the offending argument, as the caller spelled it.
    message
        What was wrong and what is expected.
    """

    def __init__(self, name: str, message: str) -> None:
        self.name = name
        super().__init__(f"{name}: {message}")


class DegenerateGeometryError(ScrewkinError, ValueError):
    """Geometry that does not define the requested object (zero direction, coincident points).

    Parameters
    ----------
    message
        What is degenerate and how to fix it.
    """


class RankDeficientError(ScrewkinError):
    """A set of screws is linearly dependent where independence is required.

    Parameters
    ----------
    message
        Which screws are dependent and what that means.
    rank
        Numerical rank found.
    expected
        Rank that was required.
    """

    def __init__(self, message: str, rank: int, expected: int) -> None:
        self.rank = rank
        self.expected = expected
        super().__init__(f"{message} (rank {rank}, expected {expected})")


class NoReciprocalScrewError(ScrewkinError):
    """No screw is reciprocal to every joint of a limb except one given actuated joint.

    This happens when an actuated joint's screw lies in the span of the other joints of its limb,
    i.e. the limb is at an inverse (actuator) singularity, or the actuated set is badly chosen.

    Parameters
    ----------
    joint
        Index of the actuated joint (in the limb's joint list) that has no such screw.
    message
        Explanation.
    """

    def __init__(self, joint: int, message: str) -> None:
        self.joint = joint
        super().__init__(message)


class SingularConfigurationError(ScrewkinError):
    """A velocity map was asked to invert a singular (or nearly singular) Jacobian.

    Parameters
    ----------
    which
        ``"Jx"`` or ``"Jq"``: the matrix that is singular.
    condition
        Its condition number (``inf`` when exactly singular).
    """

    def __init__(self, which: str, condition: float, message: str | None = None) -> None:
        self.which = which
        self.condition = condition
        super().__init__(
            message
            or (
                f"{which} is singular here (condition number {condition:.3g}); the velocity map "
                f"cannot be inverted. Move away from the singularity or use the other map."
            )
        )


class UnreachablePoseError(ScrewkinError):
    """A pose cannot be reached by one of the limbs.

    Parameters
    ----------
    limb
        Index (0-based) of the first limb that cannot reach.
    reason
        Human-readable reason, including by how much it misses.
    miss
        By how much the limb misses, in metres (``nan`` when not a distance).
    """

    def __init__(self, limb: int, reason: str, miss: float = float("nan")) -> None:
        self.limb = limb
        self.reason = reason
        self.miss = miss
        super().__init__(f"limb {limb} cannot reach the pose: {reason}")


class ForwardKinematicsError(ScrewkinError):
    """Forward kinematics did not converge to an assembly for the given motor positions.

    Parameters
    ----------
    message
        What happened and what to try.
    residual
        Norm of the loop-closure residual at the last iterate.
    iterations
        Iterations used.
    """

    def __init__(self, message: str, residual: float, iterations: int) -> None:
        self.residual = residual
        self.iterations = iterations
        super().__init__(f"{message} (residual {residual:.3g} after {iterations} iterations)")
