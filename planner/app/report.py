"""Benchmark results and their reports: the summary table (rich), Markdown and JSON.

One :class:`ScenarioResult` per scenario holds the figures ``screwplan bench`` reports: the
trajectory's duration and solve time, its peak motor speed and acceleration against the limits
(checked on a fine resampling through the inverse kinematics), with a payload its peak motor
force against the force limit, the smallest singularity margins
against their bounds, and the closed-loop tracking error and controller tick time.

JSON keys (``report.json``, ``plan.json``, ``track.json``, ``analysis.json``) follow one rule:
a key whose value has a unit ends with that unit, in the spelling of the scenario files --
``_m``, ``_m2``, ``_m_per_s``, ``_m_per_s2``, ``_rad``, ``_s``, ``_us`` (microseconds),
``_hz``, ``_n`` (newton) -- and a key without a suffix holds a dimensionless number (a margin,
a ratio, a fraction, a count), a string, a flag or a list of those. Motor figures are in metres
for every shipped robot (prismatic motors), motor forces in newtons.
"""

from __future__ import annotations

import json
import math
import platform
from dataclasses import asdict, dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Literal

import numpy as np

__all__ = [
    "ScenarioResult",
    "dump_json",
    "jsonable",
    "summary_table",
    "write_json",
    "write_markdown",
]


@dataclass
class ScenarioResult:
    """Figures of one scenario run. ``None`` where a stage did not run (or failed).

    Attributes
    ----------
    name, file, robot, task
        Scenario name, its file, the robot model and the task kind.
    status
        ``"ok"``, ``"failed"`` (planning or tracking failed, ``reason`` says why).
    reason
        The failure message, or ``""``.
    duration_s
        Trajectory duration, s.
    solve_time_s
        Wall time of the planner call, s.
    peak_speed_m_per_s, speed_limit_m_per_s, speed_ratio
        The largest ``|qdot_j| / qdot_max_j`` over the trajectory (``speed_ratio``) and the speed
        and limit on that axis.
    peak_acceleration_m_per_s2, acceleration_limit_m_per_s2, acceleration_ratio
        Same for ``|qddot_j|``.
    peak_force_n, force_limit_n, force_ratio
        With a payload: the largest motor force over its limit (``force_ratio``, per axis, or
        per foot with only a foot force limit) and the force and limit on that axis, N; without
        a force limit the largest ``|tau_j|`` and no limit or ratio. ``None`` without a payload.
    closed_loop_peak_force_n, closed_loop_force_ratio
        The same of the closed loop's commands (inverse dynamics of the command twists and
        their rates at the true poses), when it was tracked.
    min_inverse_margin, inverse_margin_bound, min_forward_margin, forward_margin_bound
        Smallest margins along the trajectory and their bounds (dimensionless).
    violations
        Limit or margin violations found on the fine resampling (empty when all hold).
    tracking_error_max_m, tracking_error_rms_m
        Position tracking error of the closed loop, m.
    orientation_error_max_rad
        Largest orientation tracking error, rad.
    tick_median_us, tick_p99_us, tick_p99_9_us, tick_max_us
        Controller tick time (kinematics + QP), microseconds.
    iterations_median, iterations_max, ticks_over_period
        Solver iterations per tick and the ticks that took longer than the control period.
    files
        Files written for this scenario (relative to the report folder).
    notes
        Stages that were not run and why (e.g. a closed loop whose controller cannot hold one
        of the scenario's limits yet); not failures.
    """

    name: str
    file: str
    robot: str
    task: str
    status: Literal["ok", "failed"] = "ok"
    reason: str = ""
    duration_s: float | None = None
    solve_time_s: float | None = None
    peak_speed_m_per_s: float | None = None
    speed_limit_m_per_s: float | None = None
    speed_ratio: float | None = None
    peak_acceleration_m_per_s2: float | None = None
    acceleration_limit_m_per_s2: float | None = None
    acceleration_ratio: float | None = None
    peak_force_n: float | None = None
    force_limit_n: float | None = None
    force_ratio: float | None = None
    closed_loop_peak_force_n: float | None = None
    closed_loop_force_ratio: float | None = None
    min_inverse_margin: float | None = None
    inverse_margin_bound: float | None = None
    min_forward_margin: float | None = None
    forward_margin_bound: float | None = None
    violations: list[str] = field(default_factory=list)
    tracking_error_max_m: float | None = None
    tracking_error_rms_m: float | None = None
    orientation_error_max_rad: float | None = None
    tick_median_us: float | None = None
    tick_p99_us: float | None = None
    tick_p99_9_us: float | None = None
    tick_max_us: float | None = None
    iterations_median: float | None = None
    iterations_max: int | None = None
    ticks_over_period: int | None = None
    files: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        """True when every stage ran."""
        return self.status == "ok"

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-ready dict (non-finite floats become ``None``)."""
        return jsonable(asdict(self))


def jsonable(v: Any) -> Any:
    """``v`` as plain JSON data, recursively: non-finite floats become ``None``, numpy arrays
    lists, numpy scalars Python numbers, tuples lists; dicts and lists are cleaned item by item.
    """
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return jsonable(v.tolist())
    if isinstance(v, np.generic):
        return jsonable(v.item())
    return v


def dump_json(doc: Any, path: str | Path) -> Path:
    """Write :func:`jsonable` ``(doc)`` to ``path`` (indented, strict JSON: no NaN or inf)."""
    path = Path(path)
    path.write_text(json.dumps(jsonable(doc), indent=2, allow_nan=False) + "\n", encoding="utf-8")
    return path


# --------------------------------------------------------------------------------------------
# formatting


def _fmt(x: float | None, spec: str = ".3g", scale: float = 1.0, unit: str = "") -> str:
    if x is None:
        return "-"
    return f"{x * scale:{spec}}{unit}"


def _against(value: float | None, limit: float | None, ratio: float | None) -> str:
    if value is None or limit is None or ratio is None:
        return "-"
    return f"{value:.3g}/{limit:.3g}\n{100 * ratio:.0f}%"


def _force(r: ScenarioResult) -> str:
    """Peak motor force over its limit in whole newtons (``peak/-`` without a limit)."""
    if r.peak_force_n is None:
        return "-"
    if r.force_limit_n is None or r.force_ratio is None:
        return f"{r.peak_force_n:.0f}/-"
    cell = f"{r.peak_force_n:.0f}/{r.force_limit_n:.0f}\n{100 * r.force_ratio:.0f}%"
    if r.closed_loop_force_ratio is not None:
        cell += f", loop {100 * r.closed_loop_force_ratio:.0f}%"
    return cell


def _margins(r: ScenarioResult) -> str:
    if r.min_inverse_margin is None or r.min_forward_margin is None:
        return "-"
    return (
        f"{r.min_inverse_margin:.3f}≥{_fmt(r.inverse_margin_bound, '.2f')}\n"
        f"{r.min_forward_margin:.3f}≥{_fmt(r.forward_margin_bound, '.2f')}"
    )


def _tracking(r: ScenarioResult) -> str:
    if r.tracking_error_max_m is None:
        return "-"
    return f"{r.tracking_error_max_m * 1e3:.3g}\n{_fmt(r.tracking_error_rms_m, '.2g', 1e3)}"


def _tick(r: ScenarioResult) -> str:
    if r.tick_median_us is None:
        return "-"
    text = f"{r.tick_median_us:.0f}\n{_fmt(r.tick_p99_us, '.0f')}"
    if r.tick_max_us is not None:
        text += f"\n{_fmt(r.tick_p99_9_us, '.0f')}\n{r.tick_max_us:.0f}"
    return text


#: ``(header, key)`` of the summary columns. Two-figure cells hold one figure a line so the
#: table fits 80 columns; the Markdown report joins the lines with `` / ``.
COLUMNS: tuple[tuple[str, str], ...] = (
    ("scenario", "name"),
    ("status", "status"),
    ("time\ns", "duration"),
    ("solve\ns", "solve"),
    ("speed m/s\npeak/limit", "speed"),
    ("accel m/s²\npeak/limit", "accel"),
    ("margins\ninv, fwd", "margins"),
    ("error\nmm", "tracking"),
    ("tick\nµs", "tick"),
)

#: The force column, after the acceleration, only when some result has a payload; the
#: peak/limit columns then get shorter headers (units only) so the table keeps 80 columns.
FORCE_COLUMN: tuple[str, str] = ("force\nN", "force")
_SHORT = {"speed": "speed\nm/s", "accel": "accel\nm/s²"}


def columns(results: list[ScenarioResult]) -> tuple[tuple[str, str], ...]:
    """The summary columns of ``results``: :data:`COLUMNS`, with :data:`FORCE_COLUMN` after
    the acceleration when any result reports a motor force."""
    if not any(r.peak_force_n is not None for r in results):
        return COLUMNS
    short = tuple((_SHORT.get(key, header), key) for header, key in COLUMNS)
    at = [key for _, key in short].index("accel") + 1
    return (*short[:at], FORCE_COLUMN, *short[at:])


def _row(r: ScenarioResult) -> dict[str, str]:
    return {
        "name": r.name,
        "status": r.status,
        "duration": _fmt(r.duration_s, ".3f"),
        "solve": _fmt(r.solve_time_s, ".3f"),
        "speed": _against(r.peak_speed_m_per_s, r.speed_limit_m_per_s, r.speed_ratio),
        "accel": _against(
            r.peak_acceleration_m_per_s2, r.acceleration_limit_m_per_s2, r.acceleration_ratio
        ),
        "force": _force(r),
        "margins": _margins(r),
        "tracking": _tracking(r),
        "tick": _tick(r),
    }


def summary_table(results: list[ScenarioResult], title: str = "screwplan bench") -> Any:
    """The summary as a :class:`rich.table.Table` (one row per scenario), readable on an
    80-column terminal: no vertical rules or padding, one figure a line in two-figure cells
    (value over limit or ratio; maximum over RMS tracking error; median over 99th-percentile
    tick time), and the scenario name folded when it must be."""
    from rich import box
    from rich.table import Table

    table = Table(title=title, header_style="bold", box=box.SIMPLE_HEAD, padding=0)
    cols = columns(results)
    for header, key in cols:
        if key == "name":
            table.add_column(header, justify="left", overflow="fold", min_width=12)
        else:
            table.add_column(header, justify="left" if key == "status" else "right", no_wrap=True)
    for r in results:
        row = _row(r)
        style = None if r.ok else "red"
        if r.ok and r.violations:
            style = "yellow"
        table.add_row(*(row[key] for _, key in cols), style=style)
    return table


def _environment() -> dict[str, str]:
    return {
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
        "python": platform.python_version(),
        "machine": platform.machine(),
        "platform": platform.platform(terse=True),
    }


def write_json(
    results: list[ScenarioResult], path: str | Path, extra: dict[str, Any] | None = None
) -> Path:
    """Write ``{"environment": ..., "scenarios": [...]}`` (plus ``extra``) to ``path``.

    Values are cleaned by :func:`jsonable` (non-finite floats, also nested in ``extra``, become
    ``null``).
    """
    doc: dict[str, Any] = {"environment": _environment()}
    doc.update(extra or {})
    doc["scenarios"] = [r.to_dict() for r in results]
    return dump_json(doc, path)


def write_markdown(
    results: list[ScenarioResult],
    path: str | Path,
    title: str = "screwplan bench report",
    extra: dict[str, Any] | None = None,
) -> Path:
    """Write the Markdown report: the summary table, failures, violations and linked plots."""
    path = Path(path)
    env = _environment()
    lines = [f"# {title}", ""]
    lines.append(
        f"Created {env['created']} on {env['platform']} ({env['machine']}), Python {env['python']}."
    )
    for k, v in (extra or {}).items():
        lines.append(f"{k}: {v}.")
    cols = columns(results)
    lines += ["", "| " + " | ".join(h.replace("\n", " ") for h, _ in cols) + " |"]
    lines.append("|" + "|".join("---" if k in ("name", "status") else "--:" for _, k in cols) + "|")
    for r in results:
        row = _row(r)
        cells = (row[k].replace("|", "/").replace("\n", " / ") for _, k in cols)
        lines.append("| " + " | ".join(cells) + " |")
    lines += [
        "",
        "Peak speed and acceleration are the largest `|qdot_j| / limit_j` and `|qddot_j| / "
        "limit_j` over the trajectory resampled at 1 kHz through the inverse kinematics; margins "
        "are the smallest inverse (per limb) and forward margins on the same samples, with their "
        "bounds; tracking error is the closed-loop position error of the platform."
        + (
            " Speed, acceleration and force cells are peak / limit and the ratio; the force is "
            "the largest `|tau_j| / limit_j` of the motor forces (inverse dynamics of the "
            "platform with its payload) on the same samples."
            if any(r.peak_force_n is not None for r in results)
            else ""
        ),
        "",
    ]
    failed = [r for r in results if not r.ok]
    if failed:
        lines += ["## Failures", ""]
        lines += [f"- **{r.name}** (`{r.file}`): {r.reason}" for r in failed]
        lines.append("")
    noted = [r for r in results if r.notes]
    if noted:
        lines += ["## Notes", ""]
        lines += [f"- **{r.name}**: " + "; ".join(r.notes) for r in noted]
        lines.append("")
    flagged = [r for r in results if r.violations]
    if flagged:
        lines += ["## Limit violations on the resampled trajectory", ""]
        for r in flagged:
            lines.append(f"- **{r.name}**: " + "; ".join(r.violations[:10]))
        lines.append("")
    with_files = [r for r in results if r.files]
    if with_files:
        lines += ["## Plots", ""]
        for r in with_files:
            lines += [f"### {r.name}", ""]
            lines += [f"![{Path(f).stem}]({f})" for f in r.files if f.endswith(".png")]
            lines.append("")
    path.write_text("\n".join(lines), encoding="utf-8")
    return path
