"""Loading a sweep file into a :class:`~planner.app.sweep_spec.SweepSpec` (format there).

Every value is checked as it is read; a bad one raises :class:`~planner.errors.ScenarioError`
naming the file, the dotted key (e.g. ``parameters.limb_length_m.low``, ``scores[1].scenario``)
and what was expected. Design values are checked by the robot registry's reader
(:mod:`planner.app.robots`) at both ends of every swept range, so a design of the sweep is
refused only for a combination of values (e.g. a geometry the model's constructor rejects),
and that design is then recorded as failed with its reason.
"""

from __future__ import annotations

import hashlib
import math
import os
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from screwkin import PlatformInertia, Pose
from screwkin.dynamics import GRAVITY
from screwkin.pose import exp_so3

from ..errors import ScenarioError
from ..limits import Dynamics, SingularityMargin
from .robots import RobotSpec, robot_entry, robot_names
from .scenario import FixedPath, Scenario, load_scenario, scenarios_dir
from .sweep_spec import (
    AUTO,
    MODEL_DEFAULTS,
    MOTOR_PARAMETERS,
    RESERVED_COLUMNS,
    SCORE_KINDS,
    Constraint,
    Parameter,
    Region,
    ScenarioTask,
    Score,
    SweepSpec,
    bound_column,
)
from .toml_table import TomlTable, is_number

__all__ = ["load_sweep", "robot_spec"]

_SAMPLING = ("grid", "random", "latin_hypercube")
_MAX_DESIGNS = 1_000_000
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_MODEL = "tsai_tahmasebi"


# --------------------------------------------------------------------------------------------
# the design -> robot spec


def robot_spec(
    model: str,
    values: Mapping[str, float],
    robot: Mapping[str, Any] | None = None,
    path: str | os.PathLike[str] = "<sweep>",
) -> RobotSpec:
    """The registry's spec of one design: its robot keys read as a ``[robot]`` table would be.

    ``values`` holds the design's numeric parameters (motor-range ones are ignored), ``robot``
    the other robot keys of ``[design]`` (``branches``, arrays).

    Raises
    ------
    ScenarioError
        Naming ``design.<key>`` for a value the robot's reader refuses, or an unknown key.
    """
    data = dict(robot or {})
    data.update({k: float(v) for k, v in values.items() if k not in MOTOR_PARAMETERS})
    return robot_entry(model).read(TomlTable(Path(path), "design", data))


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


def _load_task(
    t: TomlTable, sweep_path: Path, cache: dict[Path, Scenario], model: str
) -> ScenarioTask:
    file = _resolve_scenario(t, "scenario", sweep_path)
    samples = t.integer("samples", 60, low=10)
    if file not in cache:
        cache[file] = load_scenario(file, check_poses=False)
    scenario = cache[file]
    if scenario.robot.model != model:
        raise t.error(
            "scenario",
            f"{file.name} is for a {scenario.robot.model} robot; this sweep designs {model} "
            f"robots (design.model); use a {model} scenario",
        )
    if not robot_entry(model).fixed_paths:
        raise t.error(
            "scenario",
            f"a {model} robot takes no path interpolated in pose space (it leaves the motion "
            "manifold), so it has no task scores; score its regions only",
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
    x_range, y_range, z_range = (_range_pair(t, k) for k in ("x_m", "y_m", "z_m"))
    if not isinstance(x_range, tuple) or not isinstance(y_range, tuple):
        raise t.error("x_m" if not isinstance(x_range, tuple) else "y_m", "need [low, high]")
    ranges = [x_range, y_range]
    if isinstance(z_range, tuple):
        ranges.append(z_range)
        height = None
    else:
        height = float(z_range)
    dims = len(ranges)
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
    axes = tuple(np.linspace(lo, hi, n) for (lo, hi), n in zip(ranges, pts, strict=True))
    return Region(name, axes, height, exp_so3(np.radians(np.asarray(rot, dtype=float))))


def _parameter(t: TomlTable, name: str) -> Parameter:
    if not _NAME.match(name):
        raise t.error("", "parameter names are letters, digits and underscores")
    lo, hi, low_open = -math.inf, math.inf, False
    unit = "deg" if name.endswith("_deg") else "m" if name.endswith("_m") else ""
    if name in MOTOR_PARAMETERS:
        _, lo, hi, low_open = MOTOR_PARAMETERS[name]
    if t.has("values"):
        if t.has("low") or t.has("high") or t.has("points"):
            raise t.error("values", "give either values or low/high(/points), not both")
        raw = t.raw("values")
        if not (isinstance(raw, list) and raw):
            raise t.error("values", f"expected a non-empty list of numbers{_in(unit)}")
        vals = tuple(t.check_number("values", v, lo, hi, low_open, False, unit) for v in raw)
        t.finish()
        return Parameter(name, min(vals), max(vals), values=vals)
    low = t.number("low", low=lo, high=hi, low_open=low_open, unit=unit)
    high = t.number("high", low=lo, high=hi, low_open=low_open, unit=unit)
    if not low < high:
        raise t.error("high", f"must be above low ({low:g}{_in(unit)}), got {high:g}")
    points = t.integer("points", None, low=2)
    t.finish()
    return Parameter(name, low, high, points=points)


def _in(unit: str) -> str:
    return f" {unit}" if unit else ""


def _design(t: TomlTable | None) -> tuple[str, dict[str, float], dict[str, Any]]:
    """``(model, numeric fixed values, other robot keys)`` of the ``[design]`` table."""
    if t is None:
        return _MODEL, dict(MODEL_DEFAULTS[_MODEL]), {}
    model = t.string("model", _MODEL, choices=robot_names())
    numeric: dict[str, float] = {}
    other: dict[str, Any] = {}
    for key in list(t.data):
        if key == "model":
            continue
        if key in MOTOR_PARAMETERS:
            _, lo, hi, low_open = MOTOR_PARAMETERS[key]
            if key == "motor_travel_m" and t.raw(key) == math.inf:
                numeric[key] = math.inf
                continue
            numeric[key] = t.number(key, low=lo, high=hi, low_open=low_open, unit="m")
        elif is_number(t.raw(key)):
            numeric[key] = t.number(key)
        else:
            other[key] = t.raw(key)
    t.finish()
    defaults = MODEL_DEFAULTS.get(model, {})
    general = any(isinstance(v, list) for v in other.values())
    fixed = {k: v for k, v in defaults.items() if not general or k in MOTOR_PARAMETERS}
    fixed.update(numeric)
    return model, fixed, other


def _check_motor_range(path: Path, names: set[str], values: Mapping[str, float]) -> None:
    if "motor_travel_m" in names and names & {"motor_lower_m", "motor_upper_m"}:
        travel = values.get("motor_travel_m", math.inf)
        if "motor_travel_m" in values and not math.isfinite(travel):
            return
        raise ScenarioError(
            str(path),
            "design.motor_travel_m",
            "give the motor range once: motor_travel_m (-T..T) or motor_lower_m/motor_upper_m",
        )


def _check_designs(
    path: Path,
    model: str,
    fixed: Mapping[str, float],
    robot: Mapping[str, Any],
    parameters: Sequence[Parameter],
) -> None:
    """Read the design at the low end of every range, and with each parameter at its high end,
    through the robot's reader; a refusal names the parameter's key."""
    swept = {p.name for p in parameters}
    names = set(fixed) | swept
    _check_motor_range(path, names, fixed)
    low = dict(fixed) | {p.name: p.low for p in parameters}
    trials = [(low, "low")] + [(low | {p.name: p.high}, "high") for p in parameters]
    for values, end in trials:
        try:
            robot_spec(model, values, robot, path)
        except ScenarioError as exc:
            key = exc.key.removeprefix("design.")
            if key in swept:
                message = str(exc).split(f"{exc.key}: ", 1)[-1]
                where = f"parameters.{key}"
                if not message.startswith("unknown key"):
                    where += f".{end}"
                else:
                    message = f"not a design parameter of a {model} robot: {message}"
                raise ScenarioError(str(path), where, message) from None
            raise
        lower = values.get("motor_lower_m", -math.inf)
        upper = values.get("motor_upper_m", math.inf)
        if not lower < upper:
            key = "motor_upper_m"
            where = f"parameters.{key}.{end}" if key in swept else f"design.{key}"
            raise ScenarioError(
                str(path), where, f"motor_upper_m must be above motor_lower_m ({lower:g} m)"
            )


_SCORE_KEYS = {
    "reachable_volume": ("region",),
    "free_volume": ("region", "margin"),
    "min_inverse_margin": ("region",),
    "min_forward_margin": ("region",),
    "holding_force": ("region", "payload"),
    "duration": ("scenario", "samples"),
    "peak_motor_speed": ("scenario", "samples", "duration_s"),
}


def _score(
    t: TomlTable, regions: dict[str, Region], sweep_path: Path, cache: dict, model: str
) -> Score:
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
    region = margin = task = duration = payload = None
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
        if kind == "holding_force":
            payload = _holding_payload(t.table("payload"))
    else:
        task = _load_task(t, sweep_path, cache, model)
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
    return Score(name, kind, sense, region, margin, task, duration, payload)


def _holding_payload(t: TomlTable) -> Dynamics:
    """A ``holding_force`` score's ``payload``: ``mass_kg``, ``com_offset_m``,
    ``gravity_m_per_s2`` (the statics needs no inertia tensor)."""
    mass = t.number("mass_kg", low=0.0, low_open=True, high=1e5, unit="kg")
    com = t.array("com_offset_m", (3,), np.zeros(3), unit="m")
    gravity = t.array("gravity_m_per_s2", (3,), np.asarray(GRAVITY), unit="m/s^2")
    t.finish()
    return Dynamics(PlatformInertia.point_mass(mass, com), gravity)


def _fingerprint(files: Sequence[Path]) -> str:
    h = hashlib.sha256()
    for f in files:
        h.update(f.read_bytes())
        h.update(b"\0")
    return h.hexdigest()


def _batch_size(meta: TomlTable) -> int | str:
    raw = meta.raw("batch_size", AUTO)
    if raw == AUTO:
        return AUTO
    return meta.integer("batch_size", low=1)


def _sampling(root: TomlTable) -> tuple[str, int]:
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
    return method, samples


def _parameters(root: TomlTable, path: Path, method: str, given: set[str]) -> list[Parameter]:
    ptable = root.table("parameters", {})
    parameters = [_parameter(ptable.table(name), name) for name in list(ptable.data)]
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
        if p.name in given:
            raise ScenarioError(
                str(path),
                f"design.{p.name}",
                f"is swept in [parameters.{p.name}]; give it in one place only",
            )
    return parameters


def _constraints(root: TomlTable, names: Sequence[str]) -> list[Constraint]:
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
    return constraints


def _pareto(root: TomlTable, names: Sequence[str]) -> tuple[str, ...]:
    pt = root.table("pareto", {})
    chosen = pt.raw("scores", list(names))
    if not (isinstance(chosen, list) and chosen and all(isinstance(x, str) for x in chosen)):
        raise pt.error("scores", f"expected a non-empty list of score names, got {chosen!r}")
    for x in chosen:
        if x not in names:
            raise pt.error("scores", f"no score {x!r} (scores: {', '.join(names)})")
    if len(set(chosen)) != len(chosen):
        raise pt.error("scores", "lists a score twice")
    pt.finish()
    return tuple(chosen)


def load_sweep(path: str | os.PathLike[str]) -> SweepSpec:
    """Load and validate a sweep file (format: :mod:`planner.app.sweep_spec`).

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
    batch_size = _batch_size(meta)
    meta.finish()
    method, samples = _sampling(root)

    design_table = root.table("design", None)
    given = set(design_table.data) if design_table is not None else set()
    model, fixed, robot = _design(design_table)
    parameters = _parameters(root, path, method, given)
    for p in parameters:
        fixed.pop(p.name, None)
    _check_designs(path, model, fixed, robot, parameters)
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
    scores = [_score(s, regions, path, cache, model) for s in score_tables]
    names = [s.name for s in scores]
    taken = {*fixed, *(p.name for p in parameters), *RESERVED_COLUMNS, *MOTOR_PARAMETERS}
    taken |= {bound_column(s.name) for s in scores if s.kind == "duration"}
    for i, s in enumerate(scores):
        if s.name in names[:i]:
            raise ScenarioError(str(path), f"scores[{i}].name", f"{s.name!r} is used twice")
        if s.name in taken:
            raise ScenarioError(
                str(path), f"scores[{i}].name", f"{s.name!r} is a reserved column name"
            )
    constraints = _constraints(root, names)
    pareto = _pareto(root, names)
    root.finish()

    return SweepSpec(
        path=path,
        name=name,
        description=description,
        model=model,
        method=method,
        samples=samples,
        seed=seed,
        batch_size=batch_size,
        fixed=fixed,
        robot=robot,
        parameters=tuple(parameters),
        scores=tuple(scores),
        constraints=tuple(constraints),
        pareto=pareto,
        fingerprint=_fingerprint([path, *sorted(cache)]),
    )
