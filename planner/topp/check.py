"""Path limits checked along a fixed path, before it is timed.

A timing cannot change where the path goes, so the path limits (those with
:attr:`~planner.limits.Limit.rate_order` ``None``: travel, foot regions, margins, height, tilt,
cone; not the force limits, whose ``rate_order`` is ``None`` because a time stretch changes them
by two laws, :mod:`planner.limits.force`) are checked on path samples: the given poses and the
interpolated path at the check points. One loop asks every such limit of the
:class:`~planner.limits.LimitSet` for its :meth:`~planner.limits.Limit.excess` on a
:class:`~planner.trajectory.TrajectorySample` of the path (motor coordinates ``q(s)`` from the
motor spline, poses from the pose spline, margins of those poses; its ``times`` are the ``s``
values and its rates zero, which no path limit reads).

Lower mobility. The pose spline between two poses on the motion manifold of a
:class:`~screwkin.manipulators.base.LowerMobility` robot leaves the manifold by its
interpolation error, fourth order in the pose spacing. The motors follow ``q(s)``, so the
platform is at ``FK(q(s))``, on the manifold, and within about that error of the pose spline
(on the tests' 3-RPS path of 20 poses both are 2 um, of 40 poses 0.1 um).
The check therefore also bounds the model's constraint residuals on the samples: the pose
spline is accepted as the path's pose where ``|c(pose(s))| <= MANIFOLD_TOL`` (10 um), so every
path limit judged on it is judged within that distance of the pose the robot takes; where the
residuals are larger the path is refused, naming ``constraint[i]`` and ``s``, with the advice
to give more poses.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from screwkin.manipulators.base import BatchEvaluation, LowerMobility

from ..errors import LimitViolationError
from ..limits import (
    ForceLimit,
    ForwardMargin,
    InverseMargin,
    LimitSet,
    MotorLimits,
    PlatformBounds,
    SingularityMargin,
    Violation,
)
from ..trajectory.path import SplinePath
from ..trajectory.result import TrajectorySample

__all__ = ["MANIFOLD_TOL", "PATH_TOL", "check_path", "path_sample"]

#: Relative excess (in each limit's own normalisation) above which a path sample breaks a limit.
PATH_TOL = 1e-9

#: Largest constraint residual (m) of an interpolated pose of a lower-mobility robot's path.
MANIFOLD_TOL = 1e-5

_FIX = "the timing cannot fix a fixed path: change the path, the limits or the margin"


def path_sample(path: SplinePath, limits: LimitSet, s: np.ndarray) -> TrajectorySample:
    """The path at ``s`` as a :class:`TrajectorySample` for the path limits' ``excess``.

    ``times`` holds ``s``; the rates are zero; margins are evaluated only when a margin limit
    is set (otherwise NaN, which no other limit reads): by the model's compiled
    :class:`~screwkin.manipulators.base.BatchEvaluation` where it has one and every sample is
    reachable, else by its reference ``inverse_margins`` / ``forward_margin``.
    """
    model = path.model
    poses = path.pose(s)
    q = path.q(s)
    n = len(s)
    zeros = np.zeros_like(q)
    want_inv = limits.get(InverseMargin) is not None
    want_fwd = limits.get(ForwardMargin) is not None
    inv = np.full((n, model.n_limbs), np.nan)
    fwd = np.full(n, np.nan)
    batch = (
        model.evaluate_batch(poses.position, poses.rotation)
        if (want_inv or want_fwd) and isinstance(model, BatchEvaluation)
        else None
    )
    if batch is not None and bool(np.all(batch.reachable)):
        # the compiled twin of the margins (the same values to its parity tolerance, ~1e-12)
        inv = np.asarray(batch.inverse_margins, dtype=float).reshape(n, -1) if want_inv else inv
        fwd = np.asarray(batch.forward_margin, dtype=float).reshape(n) if want_fwd else fwd
    else:
        if want_inv:
            inv = np.asarray(model.inverse_margins(poses), dtype=float).reshape(n, -1)
        if want_fwd:
            fwd = np.asarray(model.forward_margin(poses), dtype=float).reshape(n)
    return TrajectorySample(s, poses, q, zeros, zeros, np.zeros((n, 6)), inv, fwd)


def check_path(
    path: SplinePath,
    limits: LimitSet | MotorLimits,
    margin: SingularityMargin | None = None,
    s_check: np.ndarray | None = None,
    bounds: PlatformBounds | None = None,
) -> None:
    """Raise :class:`LimitViolationError` at the first ``s`` where the path breaks a limit.

    Parameters
    ----------
    path
        The path.
    limits
        A :class:`LimitSet` of the path's model, or :class:`MotorLimits` (then with ``margin``
        and ``bounds`` built into one).
    s_check
        Where to check besides the path poses' own ``s`` (default: none).

    Raises
    ------
    LimitViolationError
        Naming where along the path (pose index or the poses it lies between, and ``s``) and
        every broken label there, with the values from the limits' fixed-pose checks.
    """
    if not isinstance(limits, LimitSet):
        limits = LimitSet.build(path.model, limits, margin, bounds)
    s = path.s if s_check is None else np.union1d(path.s, s_check)
    if isinstance(path.model, LowerMobility):
        _check_manifold(path, s)
    items = [
        item
        for item in limits
        if item.rate_order is None
        and not isinstance(item, ForceLimit)  # a timing changes forces (stage rows hold them)
        and item.labels(path.model)
    ]
    if not items:
        return
    sample = path_sample(path, limits, s)
    first = len(s)
    broken: dict[str, np.ndarray] = {}
    for item in items:
        for lab, e in item.excess(path.model, sample).items():
            bad = np.flatnonzero(np.asarray(e) > PATH_TOL)
            if len(bad):
                broken[lab] = np.asarray(e)
                first = min(first, int(bad[0]))
    if not broken:
        return
    k = first
    labels = [lab for lab, e in broken.items() if e[k] > PATH_TOL]
    pose, q = sample.poses[k], sample.q[k]
    # only the limits broken there are asked for their messages (a margin's costs a solve)
    culprits = [item for item in items if set(item.labels(path.model)) & set(labels)]
    records = [v for item in culprits for v in item.pose_violations(path.model, pose, q)]
    named = [
        v if v.message.startswith(v.label) else replace(v, message=f"{v.label}: {v.message}")
        for v in records
        if v.label in labels
    ]
    named += [
        Violation(lab, float(broken[lab][k]), f"{lab} exceeded by {broken[lab][k]:.3g}")
        for lab in labels
        if lab not in {v.label for v in named}
    ]
    raise LimitViolationError(_where(s[k], path), [*named, _FIX])


def _check_manifold(path: SplinePath, s: np.ndarray) -> None:
    """Refuse interpolated poses further than :data:`MANIFOLD_TOL` off the motion manifold."""
    c = np.abs(np.asarray(path.model.constraint_residuals(path.pose(s)), dtype=float))
    c = c.reshape(len(s), -1)
    if c.max() <= MANIFOLD_TOL:
        return
    k = int(np.flatnonzero(c.max(axis=1) > MANIFOLD_TOL)[0])
    msgs = [
        f"constraint[{i}]: the interpolated pose is {c[k, i]:.3g} m off the motion manifold "
        f"(more than {MANIFOLD_TOL:.0e} m)"
        for i in np.flatnonzero(c[k] > MANIFOLD_TOL)
    ]
    raise LimitViolationError(
        _where(s[k], path),
        [
            *msgs,
            "give more path poses (built with the model's complete_pose) so the spline "
            "between them stays on the manifold",
        ],
    )


def _where(s: float, path: SplinePath) -> str:
    n = len(path.s) - 1
    k = round(s * n)
    if abs(s * n - k) < 1e-9:
        return f"the path at pose {k} of {n + 1} (s = {s:.4f})"
    i = int(np.floor(s * n))
    return f"the path between poses {i} and {i + 1} (s = {s:.4f})"
