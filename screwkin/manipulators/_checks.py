"""Argument checks and tolerances shared by the robot models; private to screwkin.

Each check returns the validated value or raises :class:`~screwkin.errors.InvalidInputError`
naming the argument, what was wrong and what to pass instead. The tolerances shared by more than
one model (the leg models Gough-Stewart and 3-RPS, and their compiled twins) are defined here,
once; a tolerance of one model lives in that model's ``geometry`` module.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .._compiled import positive_finite
from ..backend import is_symbolic
from ..errors import InvalidInputError, UnreachablePoseError
from ..pose import Pose

__all__ = [
    "COINCIDENCE_TOL",
    "MAX_ITERATIONS",
    "MAX_STARTS",
    "SINGULARITY_TOL",
    "characteristic_length_of",
    "check_leg_lengths",
    "check_pose",
    "check_solver_settings",
    "check_starts",
    "finite_array",
    "plain_forward_arguments",
    "plain_pose",
    "positive_lengths",
    "real_number",
    "single_numeric",
    "unit_margins",
]

#: Distance (relative to the geometry's scale, or metres for a leg length) below which two joint
#: centres count as coincident (leg models and their compiled kernels, which read it as a
#: compile-time constant).
COINCIDENCE_TOL = 1e-9

#: Default tolerance on the margins and on normalised singular values in ``singularity`` (leg
#: models).
SINGULARITY_TOL = 1e-6

#: Largest ``max_iterations`` of the models' forward kinematics.
MAX_ITERATIONS = 100_000


def check_pose(pose: Any) -> Pose:
    """``pose`` itself when it is a :class:`~screwkin.pose.Pose` (numeric or symbolic)."""
    if not isinstance(pose, Pose):
        raise InvalidInputError(
            "pose", f"expected a screwkin.Pose, got {type(pose).__name__}; build one with Pose()"
        )
    return pose


def single_numeric(pose: Any, what: str) -> Pose:
    """``pose`` when it is one numeric pose (no batch, not symbolic); ``what`` names the call."""
    pose = check_pose(pose)
    if pose.is_symbolic or pose.batch_shape != ():
        raise InvalidInputError(
            "pose", f"{what} takes one numeric pose; loop over a batch or use the batched calls"
        )
    return pose


def plain_pose(pose: Any) -> bool:
    """True for one numeric :class:`Pose` with float64 C-contiguous arrays (what the compiled
    kernels take as they are; anything else goes through :func:`single_numeric` first)."""
    if not isinstance(pose, Pose):
        return False
    p, R = pose.position, pose.rotation
    return (
        type(p) is np.ndarray
        and type(R) is np.ndarray
        and p.shape == (3,)
        and R.shape == (3, 3)
        and p.dtype == np.float64
        and R.dtype == np.float64
        and p.flags.c_contiguous
        and R.flags.c_contiguous
    )


def plain_forward_arguments(
    lengths: Any, n: int, guess: Any, tolerance: Any, max_iterations: Any
) -> bool:
    """True when forward-kinematics arguments are already valid and in the kernels' types: a
    float64 ``(n,)`` array of positive finite lengths, a :func:`plain_pose` guess, a float
    tolerance in ``(0, inf)`` and an int ``max_iterations`` in ``[1, MAX_ITERATIONS]``. The
    real-time path of a model's ``forward_kinematics`` skips its checks then (a ``False`` is no
    error: the checked path runs and names what is wrong)."""
    return (
        type(lengths) is np.ndarray
        and lengths.shape == (n,)
        and lengths.dtype == np.float64
        and type(tolerance) is float
        and 0.0 < tolerance < math.inf
        and type(max_iterations) is int
        and 1 <= max_iterations <= MAX_ITERATIONS
        and plain_pose(guess)
        and bool(positive_finite(lengths))
    )


def finite_array(
    x: Any, shape: tuple[int, ...], name: str, expected: str | None = None
) -> np.ndarray:
    """A new float64 array of ``x`` with shape ``shape`` and finite entries.

    ``expected`` describes the argument in the message when ``x`` is not numbers at all
    (default ``"a {shape} array of numbers"``).
    """
    try:
        arr = np.array(x, dtype=float)
    except (TypeError, ValueError) as exc:
        what = f"a {shape} array of numbers" if expected is None else expected
        raise InvalidInputError(name, f"expected {what}") from exc
    if arr.shape != shape:
        raise InvalidInputError(name, f"expected shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InvalidInputError(name, "contains NaN or infinite entries")
    return arr


def real_number(value: Any, name: str, expected: str = "a real number") -> float:
    """``float(value)`` for a real number (not a string); ``expected`` describes it in errors."""
    try:
        if isinstance(value, str | bytes):
            raise TypeError(f"{type(value).__name__} is not a number")
        return float(value)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(name, f"must be {expected}, got {value!r}") from exc


def positive_lengths(**lengths: Any) -> None:
    """Check that every keyword value is a positive finite length (metres), in the order given.

    Values must be real numbers (not strings); anything else raises InvalidInputError too.
    """
    for name, value in lengths.items():
        x = real_number(value, name, "a positive length in metres (a number)")
        if not (math.isfinite(x) and x > 0):
            raise InvalidInputError(name, f"must be a positive length in metres, got {value!r}")


def check_leg_lengths(lengths: Any) -> None:
    """Raise if a numeric leg length is at most ``COINCIDENCE_TOL`` metres (joint centres meet).

    ``lengths`` is ``(..., n)`` numeric (legs on the last axis, any batch) or symbolic (not
    checked). The error names the first leg that is too short anywhere in the batch, with its
    smallest length.

    Raises
    ------
    UnreachablePoseError
        For a zero-length leg, with ``miss`` its length (m).
    """
    if is_symbolic(lengths):
        return
    arr = np.asarray(lengths, dtype=float)
    short = arr <= COINCIDENCE_TOL
    if np.any(short):
        legs = arr.reshape(-1, arr.shape[-1])
        i = int(np.flatnonzero(short.reshape(legs.shape).any(axis=0))[0])
        miss = float(legs[:, i].min())
        raise UnreachablePoseError(
            i,
            f"the joint centres A_{i} and B_{i} coincide (leg length {miss:.3g} m); "
            "a leg must have positive length",
            miss=miss,
        )


def characteristic_length_of(value: float | None, platform_points: np.ndarray) -> float:
    """The forward margin's length ``L`` (m): ``value``, by default the platform circumradius
    ``max_i |b_i|`` of the ``(n, 3)`` ``platform_points``; it must be positive and finite."""
    if value is None:
        value = float(np.linalg.norm(platform_points, axis=1).max())
    L = float(value)
    if not (math.isfinite(L) and L > 0):
        raise InvalidInputError(
            "characteristic_length", f"must be a positive length in metres, got {L!r}"
        )
    return L


def unit_margins(pose: Pose, n: int) -> Any:
    """Constant inverse margins 1 of ``n`` limbs: ``(..., n)`` ones, or an ``n x 1`` CasADi
    constant of the pose's symbolic kind (SX or MX)."""
    if pose.is_symbolic:
        kind = type(pose.position) if is_symbolic(pose.position) else type(pose.rotation)
        return kind.ones(n, 1)
    return np.ones((*pose.batch_shape, n))


#: Largest ``n_starts`` of a multi-start forward-kinematics search (bounds its run time).
MAX_STARTS = 1_000_000


def check_starts(n_starts: Any) -> int:
    """``n_starts`` of a multi-start search as an ``int`` in ``[1, MAX_STARTS]``, or
    :class:`InvalidInputError` naming it."""
    if isinstance(n_starts, bool) or not isinstance(n_starts, (int, np.integer)):
        raise InvalidInputError("n_starts", f"must be a positive integer, got {n_starts!r}")
    if not 1 <= int(n_starts) <= MAX_STARTS:
        raise InvalidInputError(
            "n_starts", f"must be an integer in [1, {MAX_STARTS}], got {n_starts!r}"
        )
    return int(n_starts)


def check_solver_settings(tolerance: Any, max_iterations: Any) -> None:
    """Refuse a forward-kinematics tolerance that is not a positive finite number (metres) and an
    iteration count outside ``[1, MAX_ITERATIONS]``, with :class:`InvalidInputError` naming the
    argument. A tolerance of 0 is refused here rather than left to fail as "did not converge":
    a residual is never exactly zero in floating point."""
    if isinstance(tolerance, bool) or not isinstance(tolerance, (int, float, np.floating)):
        raise InvalidInputError(
            "tolerance", f"expected a positive number in metres, got {tolerance!r}"
        )
    if not (math.isfinite(float(tolerance)) and float(tolerance) > 0):
        raise InvalidInputError(
            "tolerance",
            f"must be a positive finite residual in metres (e.g. 1e-12), got {tolerance!r}",
        )
    if isinstance(max_iterations, bool) or not isinstance(max_iterations, (int, np.integer)):
        raise InvalidInputError(
            "max_iterations", f"expected a positive integer, got {max_iterations!r}"
        )
    if not 1 <= int(max_iterations) <= MAX_ITERATIONS:
        raise InvalidInputError(
            "max_iterations", f"must be in [1, {MAX_ITERATIONS}], got {max_iterations!r}"
        )
