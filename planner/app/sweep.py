"""Design sweeps: the sweep file, design sampling, the design -> model builder, scores, Pareto.

A sweep evaluates many candidate Tsai-Tahmasebi designs and scores each one. Everything in this
module is a plain function of one design (no Dask, no files written): the execution (serial or on
a Dask cluster), the results file and resuming live in :mod:`planner.app.sweep_runner`.

Design parameters
-----------------
==============================  ===========================================================
``platform_radius_m``           circumradius of ``B_1 B_2 B_3`` (m); ``b_i`` at 90, 210, 330 deg
``limb_length_m``               ``L_i`` of every limb (m)
``revolute_axis_angle_deg``     each ``e_i`` turned in the platform plane away from tangential:
                                ``e_i = cos(a) t_i + sin(a) o_i`` (``t_i`` tangential, ``o_i``
                                outward radial; ``a = 0`` is :meth:`TsaiTahmasebi.symmetric`)
``motor_travel_m``              half-width ``T`` of the square base area the feet move on:
                                ``-T <= q_j <= T`` on every motor axis
==============================  ===========================================================

A sweep file (TOML, SI units in the key names as in :mod:`planner.app.scenario`)::

    [sweep]
    name = "tt-design"
    seed = 1
    batch_size = 8                       # designs per task on a cluster

    [sampling]
    method = "latin_hypercube"           # "grid", "random" or "latin_hypercube"
    samples = 64                         # random / latin_hypercube

    [design]                             # the values of the parameters that are not swept
    limb_length_m = 0.25                 # (defaults: 0.10 m, 0.25 m, 0 deg, no travel limit)
    motor_travel_m = 0.45
    branches = [1, 1, 1]

    [parameters.platform_radius_m]       # swept: a range (low, high; and points for a grid)
    low = 0.07
    high = 0.14
    [parameters.revolute_axis_angle_deg]
    values = [0.0, 15.0, 30.0]           # ... or a list of values

    [regions.work]                       # a grid of positions at one orientation
    x_m = [-0.12, 0.12]
    y_m = [-0.12, 0.12]
    z_m = [0.06, 0.26]                   # a number instead of a range: an x-y slice (m^2)
    points = [25, 25, 21]
    rotvec_deg = [0.0, 0.0, 0.0]

    [[scores]]
    name = "free_volume_m3"
    kind = "free_volume"                 # see SCORE_KINDS
    region = "work"
    margin = { inverse = 0.2, forward = 0.05 }

    [[scores]]
    name = "pick_time_s"
    kind = "duration"
    scenario = "pick_and_place"          # a shipped scenario, or a .toml path (relative to here)

    [[constraints]]
    score = "pick_time_s"
    max = 2.0

    [pareto]
    scores = ["free_volume_m3", "pick_time_s"]

Scores (all finite floats, or ``inf`` for a task the design cannot perform; never NaN)
--------------------------------------------------------------------------------------
* ``reachable_volume``: measure (m^3, or m^2 on a slice) of the region's reachable set with the
  feet inside the motor travel (:func:`screwkin.workspace.workspace_volume`);
* ``free_volume``: measure of its singularity-free part for ``margin``;
* ``min_inverse_margin`` / ``min_forward_margin``: the smallest margin over the region's grid, an
  unreachable grid point counting as 0 (a design that cannot reach the whole region scores 0);
* ``duration``: time-optimal duration (s) of a scenario's task under the scenario's motor limits
  and margin, with the design's travel (:func:`planner.time_optimal_along_path`), along the
  scenario's fixed path or, for point-to-point and waypoint tasks, along the geodesic polyline
  through its start, waypoints and goal; ``inf`` when the design cannot follow the path;
* ``peak_motor_speed``: ``max_{t, j} |qdot_j|`` (m/s) when the same path is run in ``duration_s``
  with the minimum-jerk time law ``s = 10 tau^3 - 15 tau^4 + 6 tau^5``, ``tau = t / duration_s``:
  ``qdot = q'(s) sdot``; ``inf`` when the design cannot follow the path.

The Pareto front (:func:`pareto_front`) is taken over the designs that were evaluated, hold every
constraint and have finite values of the chosen scores, each score with its sense (``min`` or
``max``).
"""

from __future__ import annotations

import hashlib
import itertools
import math
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal, cast

import numpy as np

from screwkin import Pose
from screwkin.pose import exp_so3

from ..errors import InfeasibleProblemError, LimitViolationError, PlannerError, ScenarioError
from ..limits import MotorLimits, SingularityMargin
from .robots import TsaiTahmasebiSpec, read_branches
from .scenario import FixedPath, Scenario, load_scenario, scenarios_dir
from .toml_table import TomlTable

__all__ = [
    "PARAMETERS",
    "SCORE_KINDS",
    "Constraint",
    "Design",
    "DesignResult",
    "Parameter",
    "Region",
    "ScenarioTask",
    "Score",
    "SweepSpec",
    "build_model",
    "design_limits",
    "evaluate_design",
    "free_volume",
    "load_sweep",
    "min_margins",
    "pareto_front",
    "peak_motor_speed",
    "reachable_volume",
    "region_map",
    "region_score",
    "sample_designs",
    "scenario_duration",
]

#: Design parameters: name -> (description, smallest allowed, largest allowed, default).
PARAMETERS: dict[str, tuple[str, float, float, float]] = {
    "platform_radius_m": ("platform circumradius, m", 0.0, 10.0, 0.10),
    "limb_length_m": ("limb length, m", 0.0, 10.0, 0.25),
    "revolute_axis_angle_deg": ("revolute axis angle from tangential, deg", -90.0, 90.0, 0.0),
    "motor_travel_m": ("half-width of the motor travel, m", 0.0, 10.0, math.inf),
}

#: Score kinds -> (what they need, default sense).
SCORE_KINDS: dict[str, tuple[str, str]] = {
    "reachable_volume": ("region", "max"),
    "free_volume": ("region", "max"),
    "min_inverse_margin": ("region", "max"),
    "min_forward_margin": ("region", "max"),
    "duration": ("scenario", "min"),
    "peak_motor_speed": ("scenario", "min"),
}

#: Columns of the results table that are not parameters or scores.
RESERVED_COLUMNS = ("design_id", "status", "feasible", "violations", "notes", "error")

_SAMPLING = ("grid", "random", "latin_hypercube")
_MAX_DESIGNS = 1_000_000
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")

Sense = Literal["min", "max"]


# --------------------------------------------------------------------------------------------
# typed sweep description


@dataclass(frozen=True)
class Parameter:
    """One swept design parameter: a range ``[low, high]`` or explicit ``values``.

    ``points`` is the number of grid values over the range (grid sampling only).
    """

    name: str
    low: float
    high: float
    points: int | None = None
    values: tuple[float, ...] | None = None

    def grid(self) -> np.ndarray:
        """The values a grid sweep takes."""
        if self.values is not None:
            return np.asarray(self.values, dtype=float)
        return np.linspace(self.low, self.high, self.points)

    def from_unit(self, u: np.ndarray) -> np.ndarray:
        """Map samples ``u in [0, 1)`` to the range (uniformly) or to the listed values."""
        u = np.asarray(u, dtype=float)
        if self.values is not None:
            k = np.minimum((u * len(self.values)).astype(int), len(self.values) - 1)
            return np.asarray(self.values, dtype=float)[k]
        return self.low + u * (self.high - self.low)


@dataclass(frozen=True)
class Region:
    """A grid of platform positions at one orientation.

    ``axes`` holds the grid coordinates ``(x, y, z)`` (a volume, m^3) or ``(x, y)`` with the
    slice height ``height`` (an area, m^2); metres.
    """

    name: str
    axes: tuple[np.ndarray, ...]
    height: float | None
    rotation: np.ndarray

    @property
    def unit(self) -> str:
        """``"m^3"`` or ``"m^2"``."""
        return f"m^{len(self.axes)}"


@dataclass(frozen=True)
class ScenarioTask:
    """A scenario's task prepared for scoring: its path poses, limits and margin."""

    name: str
    path: Path
    poses: Pose
    limits: MotorLimits
    margin: SingularityMargin


@dataclass(frozen=True)
class Score:
    """One score column.

    Attributes
    ----------
    name
        Column name.
    kind
        One of :data:`SCORE_KINDS`.
    sense
        ``"min"`` or ``"max"``: which direction is better.
    region
        The region (region kinds).
    margin
        Thresholds of ``free_volume``.
    task
        The scenario task (``duration``, ``peak_motor_speed``).
    duration
        Fixed duration of ``peak_motor_speed``, s.
    """

    name: str
    kind: str
    sense: Sense
    region: Region | None = None
    margin: SingularityMargin | None = None
    task: ScenarioTask | None = None
    duration: float | None = None


@dataclass(frozen=True)
class Constraint:
    """``min <= score <= max`` (either bound may be absent)."""

    score: str
    min: float | None = None
    max: float | None = None

    def violation(self, value: float) -> str | None:
        """A description of how ``value`` breaks the constraint, or ``None``."""
        if self.min is not None and not value >= self.min:
            return f"{self.score} = {value:.6g} below {self.min:.6g}"
        if self.max is not None and not value <= self.max:
            return f"{self.score} = {value:.6g} above {self.max:.6g}"
        return None


@dataclass(frozen=True)
class Design:
    """One candidate design: its id in the sweep and every parameter's value (SI, deg)."""

    id: int
    values: Mapping[str, float]


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep file.

    Attributes
    ----------
    path
        The sweep file.
    name, description
        Short name and description.
    method
        ``"grid"``, ``"random"`` or ``"latin_hypercube"``.
    samples
        Number of designs of a random or Latin-hypercube sweep.
    seed
        Seed of the random samplers.
    batch_size
        Designs per task when run on a cluster.
    fixed
        Value of every parameter that is not swept.
    branches
        IK branch of each limb.
    parameters
        The swept parameters, in file order.
    scores
        The score columns, in file order.
    constraints
        Constraints on scores.
    pareto
        Names of the scores whose Pareto front is reported.
    fingerprint
        SHA-256 of the sweep file and every scenario file it uses: results of one sweep are
        resumed only by the same sweep.
    """

    path: Path
    name: str
    description: str
    method: str
    samples: int
    seed: int
    batch_size: int
    fixed: Mapping[str, float]
    branches: tuple[int, int, int]
    parameters: tuple[Parameter, ...]
    scores: tuple[Score, ...]
    constraints: tuple[Constraint, ...]
    pareto: tuple[str, ...]
    fingerprint: str = field(repr=False, default="")

    @property
    def parameter_names(self) -> tuple[str, ...]:
        """Every design parameter (swept first, in file order, then the fixed ones)."""
        swept = tuple(p.name for p in self.parameters)
        return swept + tuple(k for k in PARAMETERS if k not in swept)

    @property
    def score_names(self) -> tuple[str, ...]:
        """The score column names."""
        return tuple(s.name for s in self.scores)

    @property
    def columns(self) -> tuple[str, ...]:
        """Columns of the results table, in order."""
        head = ("design_id", "status", "feasible")
        return head + self.parameter_names + self.score_names + ("violations", "notes", "error")

    def senses(self, names: Sequence[str] | None = None) -> tuple[Sense, ...]:
        """Senses of the named scores (default: the Pareto scores)."""
        by_name = {s.name: s.sense for s in self.scores}
        return tuple(by_name[n] for n in (self.pareto if names is None else names))


@dataclass(frozen=True)
class DesignResult:
    """The outcome of one design.

    Attributes
    ----------
    design_id
        The design's id.
    status
        ``"ok"`` (every score computed) or ``"failed"`` (an error; see ``error``).
    values
        Parameter values.
    scores
        Score values (empty when failed); ``inf`` where a task cannot be performed.
    feasible
        True when every constraint holds (False when failed).
    violations
        Broken constraints.
    notes
        Why a task score is ``inf``.
    error
        ``"ExceptionType: message"`` of a failed design, else ``""``.
    """

    design_id: int
    status: Literal["ok", "failed"]
    values: Mapping[str, float]
    scores: Mapping[str, float]
    feasible: bool
    violations: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()
    error: str = ""

    def row(self, spec: SweepSpec) -> dict[str, Any]:
        """The result as one row of the results table (``spec.columns``)."""
        out: dict[str, Any] = {
            "design_id": self.design_id,
            "status": self.status,
            "feasible": self.feasible,
        }
        for name in spec.parameter_names:
            out[name] = float(self.values[name])
        for name in spec.score_names:
            out[name] = float(self.scores[name]) if name in self.scores else None
        out["violations"] = "; ".join(self.violations)
        out["notes"] = "; ".join(self.notes)
        out["error"] = self.error
        return out


# --------------------------------------------------------------------------------------------
# the design -> model builder


def build_model(values: Mapping[str, float], branches: Sequence[int] = (1, 1, 1)) -> Any:
    """The :class:`~screwkin.manipulators.TsaiTahmasebi` model of one design.

    Parameters
    ----------
    values
        ``platform_radius_m``, ``limb_length_m`` and ``revolute_axis_angle_deg`` (others
        ignored).
    branches
        IK branch of each limb.

    Raises
    ------
    screwkin.errors.ScrewkinError
        On an invalid geometry (non-positive lengths, ...), from the model's constructor.
    """
    return TsaiTahmasebiSpec(
        branches=cast("tuple[int, int, int]", tuple(branches)),
        platform_radius=float(values["platform_radius_m"]),
        limb_length=float(values["limb_length_m"]),
        axis_angle=math.radians(float(values["revolute_axis_angle_deg"])),
    ).build()


def design_limits(limits: MotorLimits, travel: float) -> MotorLimits:
    """``limits`` with the travel ``-travel <= q_j <= travel`` (unchanged for infinite travel)."""
    if not math.isfinite(travel):
        return limits
    return replace(limits, lower=-travel, upper=travel)


# --------------------------------------------------------------------------------------------
# scores: plain functions of one model


def region_map(model: Any, region: Region, travel: float = math.inf) -> Any:
    """The :class:`~screwkin.workspace.WorkspaceMap` of ``region`` with feet within ``travel``."""
    from screwkin.workspace import workspace_slice, workspace_volume

    bounds = None if not math.isfinite(travel) else (-travel, travel)
    if region.height is None:
        return workspace_volume(model, *region.axes, region.rotation, motor_bounds=bounds)
    return workspace_slice(model, *region.axes, region.height, region.rotation, motor_bounds=bounds)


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


def reachable_volume(model: Any, region: Region, travel: float = math.inf) -> float:
    """Volume (m^3; m^2 on a slice) of the reachable part of ``region`` with feet in travel."""
    return region_score("reachable_volume", region_map(model, region, travel))


def free_volume(
    model: Any, region: Region, margin: SingularityMargin, travel: float = math.inf
) -> float:
    """Volume (m^3; m^2 on a slice) of the reachable part of ``region`` where both margins are
    at least ``margin`` (:meth:`screwkin.workspace.WorkspaceMap.free`)."""
    return region_score("free_volume", region_map(model, region, travel), margin)


def min_margins(model: Any, region: Region, travel: float = math.inf) -> tuple[float, float]:
    """Smallest inverse and forward margins over the region's grid (0 at an unreachable point)."""
    wmap = region_map(model, region, travel)
    return region_score("min_inverse_margin", wmap), region_score("min_forward_margin", wmap)


def _task_path(model: Any, task: ScenarioTask, travel: float) -> tuple[Any, MotorLimits]:
    from ..topp.toppath import check_path
    from ..trajectory.path import SplinePath

    limits = design_limits(task.limits, travel)
    path = SplinePath(model, task.poses)
    check_path(path, limits, task.margin, np.linspace(0.0, 1.0, 201))
    return path, limits


def scenario_duration(model: Any, task: ScenarioTask, travel: float = math.inf) -> float:
    """Time-optimal duration (s) of the task's path under its limits, margin and ``travel``.

    Raises
    ------
    LimitViolationError, InfeasibleProblemError
        When the design cannot follow the path (unreachable, out of travel, too close to a
        singularity) or no timing holds the limits.
    """
    from ..topp.toppath import time_optimal_along_path

    limits = design_limits(task.limits, travel)
    return float(time_optimal_along_path(model, task.poses, limits, task.margin).duration)


def peak_motor_speed(
    model: Any, task: ScenarioTask, duration: float, travel: float = math.inf, samples: int = 401
) -> float:
    """Largest motor speed ``max_{t, j} |qdot_j|`` (m/s) running the task's path in ``duration``
    seconds with the minimum-jerk time law (module docstring).

    Raises
    ------
    LimitViolationError
        When the design cannot follow the path (travel, reach or margin).
    """
    path, _ = _task_path(model, task, travel)
    tau = np.linspace(0.0, 1.0, samples)
    s = tau**3 * (10 - 15 * tau + 6 * tau**2)
    sdot = 30 * tau**2 * (1 - tau) ** 2 / duration
    _, dq, _ = path.motor_derivatives(s)
    return float(np.max(np.abs(dq) * sdot[:, None]))


# --------------------------------------------------------------------------------------------
# one design


def evaluate_design(spec: SweepSpec, design: Design) -> DesignResult:
    """Build the design's model and compute every score and constraint.

    Never raises for a bad design: any exception while building or scoring it (an invalid
    geometry, a numerical failure) gives a result with ``status = "failed"`` and the error text.
    A task the design cannot perform (unreachable path, travel, margin, no feasible timing)
    scores ``inf`` with a note.
    """
    values = dict(design.values)
    try:
        model = build_model(values, spec.branches)
        travel = float(values["motor_travel_m"])
        maps: dict[str, Any] = {}
        scores: dict[str, float] = {}
        notes: list[str] = []
        for score in spec.scores:
            if score.region is not None:
                if score.region.name not in maps:
                    maps[score.region.name] = region_map(model, score.region, travel)
                value = region_score(score.kind, maps[score.region.name], score.margin)
            else:
                try:
                    if score.kind == "duration":
                        value = scenario_duration(model, score.task, travel)
                    else:
                        value = peak_motor_speed(model, score.task, score.duration, travel)
                except (LimitViolationError, InfeasibleProblemError) as exc:
                    value = math.inf
                    notes.append(f"{score.name}: {exc}")
            value = float(value)
            if math.isnan(value):
                raise PlannerError(f"score {score.name} evaluated to NaN")
            scores[score.name] = value
    except Exception as exc:  # a fault boundary: one bad design never stops a sweep
        return DesignResult(
            design.id, "failed", values, {}, False, error=f"{type(exc).__name__}: {exc}"
        )
    violations = tuple(
        v for c in spec.constraints if (v := c.violation(scores[c.score])) is not None
    )
    return DesignResult(design.id, "ok", values, scores, not violations, violations, tuple(notes))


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
    designs = []
    for i, row in enumerate(columns):
        values = dict(spec.fixed)
        values.update({p.name: float(v) for p, v in zip(params, row, strict=True)})
        designs.append(Design(i, {k: values[k] for k in spec.parameter_names}))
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
    front = np.ones(n, dtype=bool)
    step = 1024
    for start in range(0, n, step):
        block = cost[start : start + step]
        no_worse = np.all(cost[None, :, :] <= block[:, None, :], axis=2)
        better = np.any(cost[None, :, :] < block[:, None, :], axis=2)
        front[start : start + step] = ~np.any(no_worse & better, axis=1)
    return front


# --------------------------------------------------------------------------------------------
# loading


def _resolve_scenario(t: TomlTable, key: str, sweep_path: Path) -> Path:
    ref = t.string(key)
    candidate = Path(ref)
    if candidate.suffix != ".toml":
        try:
            folder = scenarios_dir()
        except ScenarioError as exc:
            raise t.error(key, f"{exc}; or give a .toml path") from None
        candidate = folder / f"{ref}.toml"
        if not candidate.is_file():
            names = ", ".join(p.stem for p in sorted(folder.glob("*.toml")))
            raise t.error(key, f"no shipped scenario {ref!r} (shipped: {names}), or a .toml path")
        return candidate
    if not candidate.is_absolute():
        candidate = sweep_path.parent / candidate
    if not candidate.is_file():
        raise t.error(key, f"scenario file {candidate} not found")
    return candidate


def _task_poses(scenario: Scenario, samples: int) -> Pose:
    task, size = scenario.task, scenario.robot.size
    if task.path is not None:
        return task.path.poses(size)
    # the loader rejects a pose that repeats the previous one, so every segment has a length
    vertices = (task.start, *task.waypoints, task.goal)
    return FixedPath(shape="polyline", samples=samples, vertices=vertices).poses(size)


def _load_task(t: TomlTable, sweep_path: Path, cache: dict[Path, Scenario]) -> ScenarioTask:
    file = _resolve_scenario(t, "scenario", sweep_path)
    samples = t.integer("samples", 60, low=10)
    if file not in cache:
        cache[file] = load_scenario(file, check_poses=False)
    scenario = cache[file]
    if scenario.robot.model != "tsai_tahmasebi":
        raise t.error(
            "scenario",
            f"{file.name} is for a {scenario.robot.model} robot; a sweep designs "
            "Tsai-Tahmasebi robots",
        )
    return ScenarioTask(
        scenario.name, file, _task_poses(scenario, samples), scenario.limits, scenario.margin
    )


def _range_pair(t: TomlTable, key: str) -> tuple[float, float] | float:
    x = t.raw(key, hint="[low, high] in m, or one number for a slice")
    if isinstance(x, (int, float)) and not isinstance(x, bool):
        return t.check_number(key, x, -10.0, 10.0, False, False, "m")
    pair = t.array(key, (2,), unit="m")
    if not pair[0] < pair[1]:
        raise t.error(key, f"need low < high, got {pair.tolist()}")
    return float(pair[0]), float(pair[1])


def _region(t: TomlTable, name: str) -> Region:
    if not _NAME.match(name):
        raise t.error("", "region names are letters, digits and underscores")
    ranges = [_range_pair(t, k) for k in ("x_m", "y_m", "z_m")]
    if not isinstance(ranges[0], tuple) or not isinstance(ranges[1], tuple):
        raise t.error("x_m" if not isinstance(ranges[0], tuple) else "y_m", "need [low, high]")
    dims = 3 if isinstance(ranges[2], tuple) else 2
    raw = t.raw("points", hint=f"an integer or {dims} integers (grid points per axis)")
    pts = [raw] * dims if isinstance(raw, int) and not isinstance(raw, bool) else raw
    if not (
        isinstance(pts, list)
        and len(pts) == dims
        and all(isinstance(p, int) and not isinstance(p, bool) and p >= 2 for p in pts)
    ):
        raise t.error("points", f"expected an integer >= 2 or {dims} such integers, got {raw!r}")
    if math.prod(pts) > 5_000_000:
        raise t.error("points", f"{math.prod(pts)} grid points per design is too many")
    rot = t.array("rotvec_deg", (3,), np.zeros(3), unit="deg")
    if np.linalg.norm(rot) > 180.0 + 1e-9:
        raise t.error("rotvec_deg", "rotation angle |rotvec| must be <= 180 deg")
    t.finish()
    axes = tuple(np.linspace(lo, hi, n) for (lo, hi), n in zip(ranges[:dims], pts, strict=True))
    height = None if dims == 3 else float(ranges[2])
    return Region(name, axes, height, exp_so3(np.radians(np.asarray(rot, dtype=float))))


def _parameter(t: TomlTable, name: str) -> Parameter:
    if name not in PARAMETERS:
        import difflib

        near = difflib.get_close_matches(name, list(PARAMETERS), n=1)
        dym = f"; did you mean {near[0]!r}?" if near else ""
        raise t.error("", f"unknown design parameter{dym} (known: {', '.join(PARAMETERS)})")
    _, lo, hi, _ = PARAMETERS[name]
    unit = "deg" if name.endswith("_deg") else "m"
    positive = lo == 0.0
    if t.has("values"):
        if t.has("low") or t.has("high") or t.has("points"):
            raise t.error("values", "give either values or low/high(/points), not both")
        raw = t.raw("values")
        if not (isinstance(raw, list) and raw):
            raise t.error("values", f"expected a non-empty list of numbers in {unit}")
        vals = tuple(t.check_number("values", v, lo, hi, positive, False, unit) for v in raw)
        t.finish()
        return Parameter(name, min(vals), max(vals), values=vals)
    low = t.number("low", low=lo, high=hi, low_open=positive, unit=unit)
    high = t.number("high", low=lo, high=hi, low_open=positive, unit=unit)
    if not low < high:
        raise t.error("high", f"must be above low ({low:g} {unit}), got {high:g} {unit}")
    points = t.integer("points", None, low=2)
    t.finish()
    return Parameter(name, low, high, points=points)


def _fixed(t: TomlTable | None) -> tuple[dict[str, float], tuple[int, int, int]]:
    fixed = {k: v[3] for k, v in PARAMETERS.items()}
    if t is None:
        return fixed, (1, 1, 1)
    for name, (_, lo, hi, default) in PARAMETERS.items():
        unit = "deg" if name.endswith("_deg") else "m"
        if name == "motor_travel_m" and t.has(name) and t.raw(name) == math.inf:
            continue
        fixed[name] = t.number(name, default, low=lo, high=hi, low_open=lo == 0.0, unit=unit)
    branches = read_branches(t)
    t.finish()
    return fixed, branches


_SCORE_KEYS = {
    "reachable_volume": ("region",),
    "free_volume": ("region", "margin"),
    "min_inverse_margin": ("region",),
    "min_forward_margin": ("region",),
    "duration": ("scenario", "samples"),
    "peak_motor_speed": ("scenario", "samples", "duration_s"),
}


def _score(t: TomlTable, regions: dict[str, Region], sweep_path: Path, cache: dict) -> Score:
    kind = t.string("kind", choices=tuple(SCORE_KINDS))
    needs, default_sense = SCORE_KINDS[kind]
    allowed = _SCORE_KEYS[kind]
    for key in {k for keys in _SCORE_KEYS.values() for k in keys} - set(allowed):
        t.known.add(key)
        if key in t.data:
            raise t.error(key, f"not used by a {kind!r} score; remove it")
    name = t.string("name", kind)
    if not _NAME.match(name):
        raise t.error("name", f"score names are letters, digits and underscores, got {name!r}")
    sense = t.string("sense", default_sense, choices=("min", "max"))
    region = margin = task = duration = None
    if needs == "region":
        ref = t.string("region")
        if ref not in regions:
            known = ", ".join(regions) or "none; add a [regions.NAME] table"
            raise t.error("region", f"no region {ref!r} (regions: {known})")
        region = regions[ref]
        if kind == "free_volume":
            m = t.table("margin", {})
            d = SingularityMargin()
            margin = SingularityMargin(
                inverse=m.number("inverse", d.inverse, low=0.0, high=1.0, high_open=True),
                forward=m.number("forward", d.forward, low=0.0, high=1.0, high_open=True),
            )
            m.finish()
    else:
        task = _load_task(t, sweep_path, cache)
        if kind == "duration" and task.limits.jerk is not None:
            raise t.error(
                "scenario",
                f"{task.path.name} has a jerk limit (limits.jerk_m_per_s3), but a duration score "
                "times the path to second order (velocity and acceleration), which cannot hold "
                "it; use a scenario without a jerk limit",
            )
        if kind == "peak_motor_speed":
            duration = t.number("duration_s", low=0.0, low_open=True, unit="s")
    t.finish()
    return Score(name, kind, sense, region, margin, task, duration)


def _fingerprint(files: Sequence[Path]) -> str:
    h = hashlib.sha256()
    for f in files:
        h.update(f.read_bytes())
        h.update(b"\0")
    return h.hexdigest()


def load_sweep(path: str | os.PathLike[str]) -> SweepSpec:
    """Load and validate a sweep file (module docstring).

    Raises
    ------
    ScenarioError
        Naming the file, the dotted key (e.g. ``parameters.limb_length_m.low``,
        ``scores[1].scenario``) and what was expected; also for a scenario file a score uses.
    """
    path = Path(path)
    root = TomlTable.from_file(path)

    meta = root.table("sweep", {})
    name = meta.string("name", path.stem)
    description = meta.string("description", "")
    seed = meta.integer("seed", 0, low=0)
    batch_size = meta.integer("batch_size", 8, low=1)
    meta.finish()

    sampling = root.table("sampling")
    method = sampling.string("method", choices=_SAMPLING)
    if method == "grid":
        sampling.known.add("samples")
        if sampling.has("samples"):
            raise sampling.error("samples", "a grid sweep takes points per parameter, not samples")
        samples = 0
    else:
        samples = sampling.integer("samples", low=1)
    sampling.finish()

    design_table = root.table("design", None)
    fixed, branches = _fixed(design_table)

    ptable = root.table("parameters", {})
    parameters = []
    for pname in list(ptable.data):
        parameters.append(_parameter(ptable.table(pname), pname))
    ptable.finish()
    if not parameters:
        raise root.error("parameters", "sweep at least one parameter ([parameters.NAME] table)")
    for p in parameters:
        if method == "grid" and p.values is None and p.points is None:
            raise ScenarioError(
                str(path), f"parameters.{p.name}.points", "a grid sweep needs points (>= 2)"
            )
        if method != "grid" and p.points is not None:
            raise ScenarioError(
                str(path), f"parameters.{p.name}.points", f"only used by a grid sweep, not {method}"
            )
    given = set(design_table.data) if design_table is not None else set()
    for p in parameters:
        if p.name in given:
            raise ScenarioError(
                str(path),
                f"design.{p.name}",
                f"is swept in [parameters.{p.name}]; give it in one place only",
            )
    n_designs = math.prod(len(p.grid()) for p in parameters) if method == "grid" else samples
    if n_designs > _MAX_DESIGNS:
        raise root.error("sampling", f"{n_designs} designs; at most {_MAX_DESIGNS} per sweep")

    rtable = root.table("regions", {})
    regions = {rname: _region(rtable.table(rname), rname) for rname in list(rtable.data)}
    rtable.finish()

    cache: dict[Path, Scenario] = {}
    score_tables = root.tables("scores")
    if not score_tables:
        raise root.error("scores", "give at least one [[scores]] table")
    scores = [_score(s, regions, path, cache) for s in score_tables]
    names = [s.name for s in scores]
    for i, s in enumerate(scores):
        if s.name in names[:i]:
            raise ScenarioError(str(path), f"scores[{i}].name", f"{s.name!r} is used twice")
        if s.name in PARAMETERS or s.name in RESERVED_COLUMNS:
            raise ScenarioError(
                str(path), f"scores[{i}].name", f"{s.name!r} is a reserved column name"
            )

    constraints = []
    for c in root.tables("constraints"):
        target = c.string("score")
        if target not in names:
            raise c.error("score", f"no score {target!r} (scores: {', '.join(names)})")
        lo = c.number("min", None)
        hi = c.number("max", None)
        if lo is None and hi is None:
            raise c.error("min", "give min, max or both")
        if lo is not None and hi is not None and not lo <= hi:
            raise c.error("max", f"must be at least min ({lo:g}), got {hi:g}")
        c.finish()
        constraints.append(Constraint(target, lo, hi))

    pt = root.table("pareto", {})
    chosen = pt.raw("scores", names)
    if not (isinstance(chosen, list) and chosen and all(isinstance(x, str) for x in chosen)):
        raise pt.error("scores", f"expected a non-empty list of score names, got {chosen!r}")
    for x in chosen:
        if x not in names:
            raise pt.error("scores", f"no score {x!r} (scores: {', '.join(names)})")
    if len(set(chosen)) != len(chosen):
        raise pt.error("scores", "lists a score twice")
    pt.finish()
    root.finish()

    return SweepSpec(
        path=path,
        name=name,
        description=description,
        method=method,
        samples=samples,
        seed=seed,
        batch_size=batch_size,
        fixed=fixed,
        branches=branches,
        parameters=tuple(parameters),
        scores=tuple(scores),
        constraints=tuple(constraints),
        pareto=tuple(chosen),
        fingerprint=_fingerprint([path, *sorted(cache)]),
    )
