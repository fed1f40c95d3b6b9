"""Design sweeps: the design -> model builder, the scores of one design, sampling, Pareto.

A sweep evaluates many candidate designs of a registered robot and scores each one. The sweep
file and its typed form are described in :mod:`planner.app.sweep_spec` (loaded by
:func:`load_sweep`, :mod:`planner.app.sweep_load`). Everything in this module is a plain
function of one design (no Dask, no files written): the execution (serial or on a Dask
cluster), the results file and resuming live in :mod:`planner.app.sweep_runner`.

A design's evaluation never raises (:func:`evaluate_design`): a task the design cannot perform
scores ``inf`` with a note, a fixed-path timing whose accuracy certificate falls short of the
tolerance is scored with the bound it reached (``<score>_bound`` column, and a note), and any
other error records the design as failed with ``"ExceptionType: message"``;
:func:`failure_reason` groups those messages.
"""

from __future__ import annotations

import itertools
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from screwkin import Pose
from screwkin.errors import ScrewkinError
from screwkin.manipulators.base import BatchEvaluation, BatchKinematics, ParallelManipulator

from ..errors import InfeasibleProblemError, LimitViolationError, PlannerError
from ..limits import Dynamics, MotorLimits, SingularityMargin
from .sweep_load import load_sweep, robot_spec
from .sweep_spec import (
    MOTOR_PARAMETERS,
    SCORE_KINDS,
    Constraint,
    Design,
    DesignResult,
    Parameter,
    Region,
    ScenarioTask,
    Score,
    SweepSpec,
    bound_column,
)

__all__ = [
    "MOTOR_PARAMETERS",
    "SCORE_KINDS",
    "Constraint",
    "Design",
    "DesignResult",
    "Parameter",
    "Region",
    "ScenarioTask",
    "Score",
    "SweepSpec",
    "bound_column",
    "build_model",
    "design_limits",
    "evaluate_design",
    "failure_reason",
    "free_volume",
    "holding_force",
    "load_sweep",
    "min_margins",
    "motor_range",
    "pareto_front",
    "peak_motor_speed",
    "reachable_volume",
    "region_map",
    "region_score",
    "sample_designs",
    "scenario_duration",
    "scenario_timing",
]

_MODEL = "tsai_tahmasebi"


# --------------------------------------------------------------------------------------------
# the design -> model builder


def build_model(
    values: Mapping[str, float],
    model: str = _MODEL,
    robot: Mapping[str, Any] | None = None,
    source: str = "<sweep>",
) -> ParallelManipulator:
    """The robot model of one design, built by the registry (:mod:`planner.app.robots`).

    Parameters
    ----------
    values
        The design's numeric parameters: the robot's ``[robot]`` keys (e.g.
        ``platform_radius_m``, ``limb_length_m``, ``revolute_axis_angle_deg``); the motor-range
        parameters are ignored.
    model
        The registered robot name.
    robot
        Its other keys (``branches``, point arrays), as TOML values.
    source
        The sweep file, named in errors.

    Raises
    ------
    ScenarioError
        For a value the robot's reader refuses (naming ``design.<key>``).
    screwkin.errors.ScrewkinError
        On a geometry the model's constructor refuses.
    """
    return robot_spec(model, values, robot, source).build()


def motor_range(values: Mapping[str, float]) -> tuple[float, float] | None:
    """``(lower, upper)`` of every motor (m) from a design's motor-range parameters, or
    ``None`` when it has none (``motor_travel_m = T``: ``(-T, T)``)."""
    travel = values.get("motor_travel_m", math.inf)
    lower = values.get("motor_lower_m", -math.inf)
    upper = values.get("motor_upper_m", math.inf)
    if math.isfinite(travel):
        lower, upper = -travel, travel
    if not (math.isfinite(lower) or math.isfinite(upper)):
        return None
    return float(lower), float(upper)


def design_limits(limits: MotorLimits, bounds: tuple[float, float] | float | None) -> MotorLimits:
    """``limits`` with the motor range ``bounds`` (``(lower, upper)``, or a travel ``T`` for
    ``(-T, T)``); unchanged for ``None`` or an infinite travel."""
    if bounds is None:
        return limits
    if not isinstance(bounds, tuple):
        if not math.isfinite(bounds):
            return limits
        bounds = (-float(bounds), float(bounds))
    return replace(limits, lower=bounds[0], upper=bounds[1])


# --------------------------------------------------------------------------------------------
# scores: plain functions of one model


class _PoseByPose:
    """:class:`BatchEvaluation` of a model without one: its ``evaluate`` pose by pose (an
    unreachable pose flagged, zeros as in :class:`BatchKinematics`)."""

    def __init__(self, model: Any) -> None:
        self.model = model
        self.n_motors = model.n_motors

    def evaluate_batch(self, positions: Any, rotations: Any) -> BatchKinematics:
        n = len(positions)
        q = np.zeros((n, self.model.n_motors))
        inv: list[np.ndarray | None] = [None] * n
        fwd = np.zeros(n)
        ok = np.zeros(n, dtype=bool)
        for k in range(n):
            try:
                state = self.model.evaluate(Pose(positions[k], rotations[k]))
            except ScrewkinError:
                continue
            q[k], inv[k], fwd[k], ok[k] = state.q, state.inverse_margins, state.forward_margin, True
        width = next((len(v) for v in inv if v is not None), self.model.n_motors)
        margins = np.array([np.zeros(width) if v is None else v for v in inv]).reshape(n, width)
        return BatchKinematics(q=q, inverse_margins=margins, forward_margin=fwd, reachable=ok)


def region_map(model: Any, region: Region, bounds: Any = None) -> Any:
    """The :class:`~screwkin.workspace.WorkspaceMap` of ``region`` with the motors within
    ``bounds`` (``(lower, upper)``, a travel ``T`` for ``(-T, T)``, or ``None``).

    A model with :class:`~screwkin.manipulators.base.BatchEvaluation` is evaluated in batches
    (compiled); any other pose by pose.
    """
    from screwkin.workspace import workspace_slice, workspace_volume

    if isinstance(bounds, int | float) and not isinstance(bounds, bool):
        bounds = None if not math.isfinite(bounds) else (-float(bounds), float(bounds))
    batch = model if isinstance(model, BatchEvaluation) else _PoseByPose(model)
    if region.height is None:
        x, y, z = region.axes
        return workspace_volume(batch, x, y, z, region.rotation, motor_bounds=bounds)
    x, y = region.axes
    return workspace_slice(batch, x, y, region.height, region.rotation, motor_bounds=bounds)


def region_score(kind: str, wmap: Any, margin: SingularityMargin | None = None) -> float:
    """The value of a region score ``kind`` (:data:`SCORE_KINDS`) on a workspace map.

    ``reachable_volume``: :meth:`~screwkin.workspace.WorkspaceMap.measure` (m^3; m^2 on a
    slice); ``free_volume``: :meth:`~screwkin.workspace.WorkspaceMap.free_measure` for
    ``margin``; ``min_inverse_margin`` / ``min_forward_margin``: the smallest margin over the
    grid (0 at an unreachable point).

    Raises
    ------
    PlannerError
        For a kind that is not a region score, or ``free_volume`` without a margin.
    """
    if kind == "reachable_volume":
        return float(wmap.measure())
    if kind == "free_volume":
        if margin is None:
            raise PlannerError("region_score: 'free_volume' needs a SingularityMargin")
        return float(wmap.free_measure(margin))
    if kind == "min_inverse_margin":
        return float(wmap.inverse_margin.min())
    if kind == "min_forward_margin":
        return float(wmap.forward_margin.min())
    region_kinds = [k for k, (needs, _) in SCORE_KINDS.items() if needs == "region"]
    raise PlannerError(f"region_score: {kind!r} is not a region score (one of {region_kinds})")


def holding_force(model: Any, wmap: Any, payload: Dynamics) -> float:
    """Force transmission: the largest motor force ``max_j |tau_j|`` (N) that holds
    ``payload`` at rest at the reachable grid points of ``wmap``
    (:meth:`planner.limits.Dynamics.static`: gravity through ``J_q^T J_F^{-T} Delta``).

    ``inf`` when a reachable grid point is at a forward singularity (the limbs cannot balance
    the load there) or none is reachable.
    """
    grid = list(np.meshgrid(*wmap.axes, indexing="ij"))
    if wmap.height is not None:
        grid.append(np.full(grid[0].shape, float(wmap.height)))
    positions = np.stack([g[wmap.reachable] for g in grid], axis=-1)
    if not len(positions):
        return math.inf
    rotations = np.broadcast_to(wmap.rotation, (len(positions), 3, 3))
    tau = payload.static(model, Pose(positions, rotations))
    return float(np.max(np.abs(tau)))


def reachable_volume(model: Any, region: Region, bounds: Any = None) -> float:
    """Volume (m^3; m^2 on a slice) of the reachable part of ``region`` with motors in range."""
    return region_score("reachable_volume", region_map(model, region, bounds))


def free_volume(model: Any, region: Region, margin: SingularityMargin, bounds: Any = None) -> float:
    """Volume (m^3; m^2 on a slice) of the reachable part of ``region`` where both margins are
    at least ``margin`` (:meth:`screwkin.workspace.WorkspaceMap.free`)."""
    return region_score("free_volume", region_map(model, region, bounds), margin)


def min_margins(model: Any, region: Region, bounds: Any = None) -> tuple[float, float]:
    """Smallest inverse and forward margins over the region's grid (0 at an unreachable point)."""
    wmap = region_map(model, region, bounds)
    return region_score("min_inverse_margin", wmap), region_score("min_forward_margin", wmap)


def _task_path(model: Any, task: ScenarioTask, bounds: Any) -> Any:
    from ..topp.toppath import check_path
    from ..trajectory.path import SplinePath

    limits = design_limits(task.limits, bounds)
    path = SplinePath(model, task.curve)
    check_path(path, limits, task.margin, np.linspace(0.0, 1.0, 201))
    return path


def scenario_timing(model: Any, task: ScenarioTask, bounds: Any = None) -> Any:
    """The time-optimal :class:`~planner.topp.toppath.TimedPathTrajectory` of the task's path
    under its limits, margin and the motor range ``bounds``; ``traj.certificate`` holds the
    bound it is certified to.

    Raises
    ------
    LimitViolationError, InfeasibleProblemError
        When the design cannot follow the path (unreachable, out of travel, too close to a
        singularity) or no timing holds the limits.
    """
    from ..topp.toppath import time_optimal_along_path

    limits = design_limits(task.limits, bounds)
    return time_optimal_along_path(model, task.curve, limits, task.margin)


def scenario_duration(model: Any, task: ScenarioTask, bounds: Any = None) -> float:
    """Time-optimal duration (s) of the task's path (:func:`scenario_timing`)."""
    return float(scenario_timing(model, task, bounds).duration)


def peak_motor_speed(
    model: Any,
    task: ScenarioTask,
    duration: float,
    bounds: Any = None,
    samples: int = 401,
    path: Any = None,
) -> float:
    """Largest motor speed ``max_{t, j} |qdot_j|`` (m/s) running the task's path in ``duration``
    seconds with the minimum-jerk time law (:mod:`planner.app.sweep_spec`).

    ``path``: the task's :class:`~planner.trajectory.path.SplinePath` for this model, already
    checked against the task's limits (e.g. by its timing); built and checked when ``None``.

    Raises
    ------
    LimitViolationError
        When the design cannot follow the path (travel, reach or margin).
    """
    if path is None:
        path = _task_path(model, task, bounds)
    tau = np.linspace(0.0, 1.0, samples)
    s = tau**3 * (10 - 15 * tau + 6 * tau**2)
    sdot = 30 * tau**2 * (1 - tau) ** 2 / duration
    _, dq, _ = path.motor_derivatives(s)
    return float(np.max(np.abs(dq) * sdot[:, None]))


# --------------------------------------------------------------------------------------------
# one design


def _task_score(
    score: Score, model: Any, bounds: Any, paths: dict[Any, Any], bound_of: dict[str, float]
) -> tuple[float, str]:
    """The value of a scenario score and a note (``""`` for none)."""
    task = score.task
    assert task is not None
    if score.kind == "duration":
        traj = scenario_timing(model, task, bounds)
        paths[task.path] = traj.path
        cert = traj.certificate
        bound_of[score.name] = cert.excess
        note = ""
        if not cert.met:
            note = (
                f"{score.name}: limits certified to within {cert.excess:.3g} between check "
                f"points (asked {cert.tolerance:.3g}; {cert.check_intervals} check intervals)"
            )
        elif cert.stretch > 1:
            note = f"{score.name}: {cert.note}"
        return float(traj.duration), note
    assert score.duration is not None  # the loader reads duration_s for peak_motor_speed
    return peak_motor_speed(model, task, score.duration, bounds, path=paths.get(task.path)), ""


def _scores(spec: SweepSpec, values: Mapping[str, float]) -> tuple[dict, dict, list[str]]:
    model = build_model(values, spec.model, spec.robot, str(spec.path))
    bounds = motor_range(values)
    maps: dict[str, Any] = {}
    paths: dict[Any, Any] = {}
    scores: dict[str, float] = {}
    bound_of: dict[str, float] = {}
    notes: list[str] = []
    for score in spec.scores:
        if score.region is not None:
            if score.region.name not in maps:
                maps[score.region.name] = region_map(model, score.region, bounds)
            wmap = maps[score.region.name]
            if score.kind == "holding_force":
                assert score.payload is not None  # the loader reads it for this kind
                value = holding_force(model, wmap, score.payload)
            else:
                value = region_score(score.kind, wmap, score.margin)
        else:
            try:
                value, note = _task_score(score, model, bounds, paths, bound_of)
            except (LimitViolationError, InfeasibleProblemError) as exc:
                value, note = math.inf, f"{score.name}: {exc}"
            if note:
                notes.append(note)
        value = float(value)
        if math.isnan(value):
            raise PlannerError(f"score {score.name} evaluated to NaN")
        scores[score.name] = value
    return scores, bound_of, notes


def evaluate_design(spec: SweepSpec, design: Design) -> DesignResult:
    """Build the design's model and compute every score and constraint.

    Never raises for a bad design: any exception while building or scoring it (an invalid
    geometry, a numerical failure) gives a result with ``status = "failed"`` and the error text.
    A task the design cannot perform (unreachable path, travel, margin, no feasible timing)
    scores ``inf`` with a note; a timing certified only to a looser bound than asked is scored,
    with its bound and a note.
    """
    values = dict(design.values)
    try:
        scores, bound_of, notes = _scores(spec, values)
    except Exception as exc:  # a fault boundary: one bad design never stops a sweep
        return DesignResult(
            design.id, "failed", values, {}, False, error=f"{type(exc).__name__}: {exc}"
        )
    violations = tuple(
        v for c in spec.constraints if (v := c.violation(scores[c.score])) is not None
    )
    return DesignResult(
        design.id, "ok", values, scores, not violations, violations, tuple(notes), "", bound_of
    )


_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")


def failure_reason(error: str, width: int = 120) -> str:
    """The kind of an error message: its numbers replaced by ``#``, cut to ``width`` characters
    (``"LimitViolationError: ... s = 0.42 ..."`` and ``"... s = 0.57 ..."`` are one reason)."""
    text = _NUMBER.sub("#", error.strip())
    return text if len(text) <= width else text[: width - 3] + "..."


# --------------------------------------------------------------------------------------------
# sampling


def sample_designs(spec: SweepSpec) -> list[Design]:
    """Every design of the sweep, ids ``0 .. N-1`` (deterministic for a given file).

    ``grid``: the full factorial of the parameters' grids (the last parameter varying fastest);
    ``random``: independent uniform samples; ``latin_hypercube``: a Latin hypercube
    (:class:`scipy.stats.qmc.LatinHypercube`), both seeded by ``sweep.seed``. A parameter given
    by ``values`` takes one of them (the unit interval split in equal parts).
    """
    params = spec.parameters
    if not params:
        columns = np.zeros((1, 0))
    elif spec.method == "grid":
        columns = np.array(list(itertools.product(*(p.grid() for p in params))), dtype=float)
    else:
        if spec.method == "random":
            u = np.random.default_rng(spec.seed).random((spec.samples, len(params)))
        else:
            from scipy.stats import qmc

            u = qmc.LatinHypercube(d=len(params), seed=spec.seed).random(spec.samples)
        columns = np.stack([p.from_unit(u[:, k]) for k, p in enumerate(params)], axis=1)
    names = spec.parameter_names
    swept = [p.name for p in params]
    fixed = [(k, float(v)) for k, v in spec.fixed.items() if k not in swept]
    designs = []
    for i, row in enumerate(columns.tolist()):
        values = dict(zip(swept, row, strict=True))
        values.update(fixed)
        designs.append(Design(i, {k: values[k] for k in names}))
    return designs


# --------------------------------------------------------------------------------------------
# Pareto front


def pareto_front(values: Any, senses: Sequence[str]) -> np.ndarray:
    """Mask of the non-dominated rows of ``values`` ``(N, k)``.

    Row ``a`` dominates row ``b`` when it is at least as good in every column and strictly better
    in one, "better" being smaller for sense ``"min"`` and larger for ``"max"``. Equal rows do not
    dominate each other (both stay on the front).

    Raises
    ------
    PlannerError
        On a shape mismatch, NaN, or a sense other than ``"min"``/``"max"``.
    """
    v = np.asarray(values, dtype=float)
    if v.ndim != 2 or v.shape[1] != len(senses):
        raise PlannerError(f"pareto_front: expected (N, {len(senses)}) values, got {v.shape}")
    if any(s not in ("min", "max") for s in senses):
        raise PlannerError(f"pareto_front: senses must be 'min' or 'max', got {list(senses)}")
    if np.isnan(v).any():
        raise PlannerError("pareto_front: values contain NaN; drop those rows first")
    sign = np.array([1.0 if s == "min" else -1.0 for s in senses])
    cost = v * sign
    n = cost.shape[0]
    # A row can only be dominated by a row before it in lexicographic order, and a dominated
    # row's dominator is itself dominated by (or is) a front row: checking each row against
    # the front found so far is enough, O(N |front| k) instead of O(N^2 k).
    order = np.lexsort(cost.T[::-1]) if n else np.zeros(0, dtype=int)
    front = np.zeros(n, dtype=bool)
    kept = np.empty((0, cost.shape[1]))
    for start in range(0, n, 256):  # each block against the front so far at once ...
        block = order[start : start + 256]
        c = cost[block]
        no_worse = np.all(kept[None, :, :] <= c[:, None, :], axis=2)
        better = np.any(kept[None, :, :] < c[:, None, :], axis=2)
        for i in block[~np.any(no_worse & better, axis=1)]:  # ... then its survivors in order
            ci = cost[i]
            if np.any(np.all(kept <= ci, axis=1) & np.any(kept < ci, axis=1)):
                continue
            front[i] = True
            kept = np.vstack([kept, ci])
    return front
