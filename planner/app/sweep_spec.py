"""The typed description of a design sweep (what a sweep file says, validated).

A sweep evaluates many candidate designs of one registered robot (:mod:`planner.app.robots`:
``tsai_tahmasebi``, ``gough_stewart``, ...) and scores each one. The file (TOML, SI units in the
key names as in :mod:`planner.app.scenario`; loaded by :func:`planner.app.sweep_load.load_sweep`)::

    [sweep]
    name = "tt-design"
    seed = 1
    batch_size = "auto"                  # designs per task: "auto" (from the measured cost)
                                         # or a positive integer

    [sampling]
    method = "latin_hypercube"           # "grid", "random" or "latin_hypercube"
    samples = 64                         # random / latin_hypercube

    [design]                             # the robot and the values that are not swept
    model = "tsai_tahmasebi"             # a registered robot (default tsai_tahmasebi)
    limb_length_m = 0.25                 # any key of that robot's [robot] table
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

Design parameters
-----------------
Every numeric key of the robot's ``[robot]`` table (its symmetric design: for
``tsai_tahmasebi`` ``platform_radius_m``, ``limb_length_m``, ``revolute_axis_angle_deg``; for
``gough_stewart`` ``base_radius_m``, ``platform_radius_m``, ``base_half_angle_deg``,
``platform_half_angle_deg``) can be swept or fixed; the registry's reader checks each design's
values (both ends of every range are checked when the file is loaded). Other keys of the robot
(``branches``, point arrays) are fixed in ``[design]``. The motor range is a design parameter
too (:data:`MOTOR_PARAMETERS`): ``motor_travel_m`` (``-T <= q_j <= T``, the planar motor area
of a Tsai-Tahmasebi robot) or ``motor_lower_m`` / ``motor_upper_m`` (e.g. the leg-length range
of a Gough-Stewart robot). It bounds the motors in every region score and replaces the travel of
every scenario's limits; without one, regions are unbounded and scenarios keep their travel.
A Tsai-Tahmasebi sweep has the defaults ``platform_radius_m = 0.10``, ``limb_length_m = 0.25``,
``revolute_axis_angle_deg = 0`` and ``motor_travel_m = inf``.

Scores (finite floats, ``inf`` for a task the design cannot perform; never NaN)
-------------------------------------------------------------------------------
* ``reachable_volume``: measure (m^3, or m^2 on a slice) of the region's reachable set with the
  motors in range (:func:`screwkin.workspace.workspace_volume`);
* ``free_volume``: measure of its singularity-free part for ``margin``;
* ``min_inverse_margin`` / ``min_forward_margin``: the smallest margin over the region's grid, an
  unreachable grid point counting as 0 (a design that cannot reach the whole region scores 0);
* ``holding_force``: force transmission, the largest motor force ``max |tau_j|`` (N) needed to
  hold a payload at rest at the region's reachable grid points (statics through the
  reciprocal screws, :meth:`planner.limits.Dynamics.static`; ``inf`` when one of them is at a
  forward singularity, where the limbs cannot balance the load). The score's ``payload`` table
  gives ``mass_kg``, ``com_offset_m`` (platform frame, default 0) and ``gravity_m_per_s2``
  (default ``[0, 0, -9.81]``); a design that reaches no grid point scores ``inf``. A
  ``[[constraints]] max`` on it is the motor force the design must not need;
* ``duration``: time-optimal duration (s) of a scenario's task under the scenario's motor limits
  and margin, with the design's motor range (:func:`planner.time_optimal_along_path`), along
  the scenario's fixed path or, for point-to-point and waypoint tasks, along the geodesic
  polyline through its start, waypoints and goal; ``inf`` when the design cannot follow the
  path. The column ``<name>_bound`` holds the relative excess of the rate limits between check
  points that the timing is certified to (:class:`planner.topp.toppath.TimingCertificate`):
  at most the 1 % tolerance. Where the chord certificate would need more than
  :data:`planner.topp.solve.MAX_GRIDPOINTS` check intervals the local one
  (:mod:`planner.topp.local_bound`) certifies it, after a uniform stretch of the timing where
  needed (then noted, with the stretch); a sampled force limit that falls short is noted too;
* ``peak_motor_speed``: ``max_{t, j} |qdot_j|`` (m/s) when the same path is run in ``duration_s``
  with the minimum-jerk time law ``s = 10 tau^3 - 15 tau^4 + 6 tau^5``, ``tau = t / duration_s``:
  ``qdot = q'(s) sdot``; ``inf`` when the design cannot follow the path.

The Pareto front (:func:`planner.app.sweep.pareto_front`) is taken over the designs that were
evaluated, hold every constraint and have finite values of the chosen scores, each score with
its sense (``min`` or ``max``).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from screwkin import Pose

from ..errors import InvalidArgumentError
from ..limits import Dynamics, MotorLimits, SingularityMargin
from ..trajectory.path import PosePath

__all__ = [
    "AUTO",
    "MODEL_DEFAULTS",
    "MOTOR_PARAMETERS",
    "RESERVED_COLUMNS",
    "SCORE_KINDS",
    "Constraint",
    "Design",
    "DesignResult",
    "Parameter",
    "Region",
    "ScenarioTask",
    "Score",
    "SweepSpec",
    "SweepSummary",
    "bound_column",
]

#: Motor-range design parameters: name -> (description, smallest, largest, open at smallest).
MOTOR_PARAMETERS: dict[str, tuple[str, float, float, bool]] = {
    "motor_travel_m": ("half-width of the motor travel, -T <= q_j <= T, m", 0.0, 10.0, True),
    "motor_lower_m": ("lower end of every motor's range, m", -10.0, 10.0, False),
    "motor_upper_m": ("upper end of every motor's range, m", -10.0, 10.0, False),
}

#: Values a sweep of a model takes for parameters neither swept nor given in ``[design]``.
MODEL_DEFAULTS: dict[str, dict[str, float]] = {
    "tsai_tahmasebi": {
        "platform_radius_m": 0.10,
        "limb_length_m": 0.25,
        "revolute_axis_angle_deg": 0.0,
        "motor_travel_m": math.inf,
    },
}

#: Score kinds -> (what they need, default sense).
SCORE_KINDS: dict[str, tuple[str, str]] = {
    "reachable_volume": ("region", "max"),
    "free_volume": ("region", "max"),
    "min_inverse_margin": ("region", "max"),
    "min_forward_margin": ("region", "max"),
    "holding_force": ("region", "min"),
    "duration": ("scenario", "min"),
    "peak_motor_speed": ("scenario", "min"),
}

#: Columns of the results table that are not parameters or scores.
RESERVED_COLUMNS = ("design_id", "status", "feasible", "violations", "notes", "error")

#: ``batch_size = "auto"``: designs per task from the measured per-design cost.
AUTO = "auto"

Sense = Literal["min", "max"]


def bound_column(score: str) -> str:
    """The column holding a ``duration`` score's certified bound: ``<score>_bound``."""
    return f"{score}_bound"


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
        if self.points is None:
            raise InvalidArgumentError(self.name, "a grid sweep needs points (>= 2) or values")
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

    @functools.cached_property
    def curve(self) -> PosePath:
        """The pose curve of :attr:`poses` (:class:`~planner.trajectory.path.PosePath`), built
        once per process: it does not depend on the design."""
        return PosePath(self.poses)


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
    payload
        The payload of ``holding_force`` (mass, centre of mass and gravity).
    """

    name: str
    kind: str
    sense: Sense
    region: Region | None = None
    margin: SingularityMargin | None = None
    task: ScenarioTask | None = None
    duration: float | None = None
    payload: Dynamics | None = None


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
    model
        The registered robot whose designs are swept.
    method
        ``"grid"``, ``"random"`` or ``"latin_hypercube"``.
    samples
        Number of designs of a random or Latin-hypercube sweep.
    seed
        Seed of the random samplers.
    batch_size
        Designs per task on a cluster, or :data:`AUTO` (sized from the measured cost).
    fixed
        Value of every numeric parameter that is not swept (robot keys and motor range).
    robot
        The other (non-numeric) keys of the robot table given in ``[design]``, as TOML values
        (``branches``, point arrays).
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
    model: str
    method: str
    samples: int
    seed: int
    batch_size: int | str
    fixed: Mapping[str, float]
    robot: Mapping[str, Any]
    parameters: tuple[Parameter, ...]
    scores: tuple[Score, ...]
    constraints: tuple[Constraint, ...]
    pareto: tuple[str, ...]
    fingerprint: str = field(repr=False, default="")

    @property
    def branches(self) -> tuple[int, ...] | None:
        """The IK branches given in ``[design]`` (``None`` when not given)."""
        b = self.robot.get("branches")
        return None if b is None else tuple(int(v) for v in b)

    @property
    def swept_names(self) -> tuple[str, ...]:
        """The swept parameters' names, in file order."""
        return tuple(p.name for p in self.parameters)

    @property
    def parameter_names(self) -> tuple[str, ...]:
        """Every design parameter (swept first, in file order, then the fixed ones)."""
        swept = tuple(p.name for p in self.parameters)
        return swept + tuple(k for k in self.fixed if k not in swept)

    @property
    def score_names(self) -> tuple[str, ...]:
        """The score column names."""
        return tuple(s.name for s in self.scores)

    @property
    def bound_names(self) -> tuple[str, ...]:
        """The certified-bound columns, one per ``duration`` score (:func:`bound_column`)."""
        return tuple(bound_column(s.name) for s in self.scores if s.kind == "duration")

    @property
    def numeric_columns(self) -> tuple[str, ...]:
        """Columns holding floats (``None`` where missing)."""
        return self.parameter_names + self.score_names + self.bound_names

    @property
    def columns(self) -> tuple[str, ...]:
        """Columns of the results table, in order."""
        head = ("design_id", "status", "feasible")
        return head + self.numeric_columns + ("violations", "notes", "error")

    def senses(self, names: Sequence[str] | None = None) -> tuple[Sense, ...]:
        """Senses of the named scores (default: the Pareto scores)."""
        by_name = {s.name: s.sense for s in self.scores}
        return tuple(by_name[n] for n in (self.pareto if names is None else names))

    def describe(self) -> dict[str, Any]:
        """The sweep as plain JSON-able data (stored in the results' metadata)."""
        return {
            "name": self.name,
            "description": self.description,
            "sweep_file": str(self.path),
            "fingerprint": self.fingerprint,
            "model": self.model,
            "method": self.method,
            "samples": self.samples,
            "seed": self.seed,
            "fixed": {k: _json_float(v) for k, v in self.fixed.items()},
            "robot": dict(self.robot),
            "parameters": [
                {"name": p.name, "low": p.low, "high": p.high, "points": p.points}
                | ({"values": list(p.values)} if p.values is not None else {})
                for p in self.parameters
            ],
            "scores": [{"name": s.name, "kind": s.kind, "sense": s.sense} for s in self.scores],
            "constraints": [
                {"score": c.score, "min": c.min, "max": c.max} for c in self.constraints
            ],
            "pareto": list(self.pareto),
            "columns": list(self.columns),
        }


@dataclass(frozen=True)
class SweepSummary:
    """What the results of a sweep need of it (from ``sweep.json``, without the sweep file):
    read its table, take its front, draw its plots.

    Attributes
    ----------
    name
        The sweep's name.
    columns, numeric_columns, swept_names, score_names
        As :class:`SweepSpec`.
    pareto
        The Pareto scores.
    score_senses
        Sense of every score.
    """

    name: str
    columns: tuple[str, ...]
    numeric_columns: tuple[str, ...]
    swept_names: tuple[str, ...]
    score_names: tuple[str, ...]
    pareto: tuple[str, ...]
    score_senses: Mapping[str, Sense]

    @classmethod
    def from_spec(cls, spec: SweepSpec) -> SweepSummary:
        """The summary of a loaded sweep."""
        return cls(
            spec.name,
            spec.columns,
            spec.numeric_columns,
            spec.swept_names,
            spec.score_names,
            spec.pareto,
            {s.name: s.sense for s in spec.scores},
        )

    @classmethod
    def from_description(cls, d: Mapping[str, Any]) -> SweepSummary:
        """The summary from :meth:`SweepSpec.describe` data (``KeyError`` if incomplete)."""
        scores = [s["name"] for s in d["scores"]]
        columns = tuple(d["columns"])
        text = {"design_id", "status", "feasible", "violations", "notes", "error"}
        return cls(
            d["name"],
            columns,
            tuple(c for c in columns if c not in text),
            tuple(p["name"] for p in d["parameters"]),
            tuple(scores),
            tuple(d["pareto"]),
            {s["name"]: s["sense"] for s in d["scores"]},
        )

    def senses(self, names: Sequence[str] | None = None) -> tuple[Sense, ...]:
        """Senses of the named scores (default: the Pareto scores)."""
        return tuple(self.score_senses[n] for n in (self.pareto if names is None else names))


def _json_float(x: float) -> float | str:
    return x if math.isfinite(x) else repr(x)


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
        Why a task score is ``inf``, and certificates that fell short of the tolerance.
    error
        ``"ExceptionType: message"`` of a failed design, else ``""``.
    bounds
        Certified bound of each ``duration`` score that has a timing (:func:`bound_column`).
    """

    design_id: int
    status: Literal["ok", "failed"]
    values: Mapping[str, float]
    scores: Mapping[str, float]
    feasible: bool
    violations: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()
    error: str = ""
    bounds: Mapping[str, float] = field(default_factory=dict)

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
        for s in spec.scores:
            if s.kind == "duration":
                b = self.bounds.get(s.name)
                out[bound_column(s.name)] = None if b is None else float(b)
        out["violations"] = "; ".join(self.violations)
        out["notes"] = "; ".join(self.notes)
        out["error"] = self.error
        return out
