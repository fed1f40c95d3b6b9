"""The ``screwplan`` command: exit codes, messages and the files each command writes."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from importlib.metadata import entry_points
from pathlib import Path

import numpy as np
import pytest

from planner import InfeasibleProblemError
from planner.app import pipeline as pipeline_module
from planner.app.cli import EXIT_FAILED, EXIT_OK, EXIT_USAGE, main
from planner.app.scenario import load_scenario, scenarios_dir
from planner.trajectory import Trajectory

# The fastest shipped scenario (a fixed path: TOPP timing, no IPOPT) drives the command tests.
FAST = scenarios_dir() / "machining_circle.toml"

SETPOINT_FILES = (
    "trajectory.csv",
    "trajectory.npz",
    "joint_trajectory.yaml",
    "joint_trajectory.json",
)

#: Unit suffixes of the JSON keys (planner.app.report) and the dimensionless keys in use.
UNIT_SUFFIXES = ("_m", "_m2", "_m_per_s", "_m_per_s2", "_rad", "_s", "_us", "_hz")
DIMENSIONLESS = {
    "speed_ratio",
    "acceleration_ratio",
    "min_inverse_margin",
    "inverse_margin_bound",
    "min_forward_margin",
    "forward_margin_bound",
    "reachable_fraction",
    "free_fraction",
    "iterations_median",
    "iterations_max",
    "ticks_over_period",
}


def _unit_rule(doc: dict) -> None:
    """Every numeric JSON value's key ends with a unit suffix or is a known dimensionless key."""
    for key, value in doc.items():
        if isinstance(value, dict):
            if key not in ("units", "controller_statuses"):  # unit strings; status counts
                _unit_rule(value)
            continue
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            assert key.endswith(UNIT_SUFFIXES) or key in DIMENSIONLESS, key


BROKEN = """\
[robot]
model = "tsai_tahmasebi"
platform_radius_m = 0.1
limb_length_m = 0.25

[limits]
velocity_m_per_s = 0.5
acceleration = 5.0
"""


def run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "planner.app.cli", *args],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )


def test_console_script_is_declared() -> None:
    """The console script is the Ctrl-C-safe wrapper ``screwplan_cli:run`` around ``main``
    (pyproject.toml)."""
    import screwplan_cli

    (ep,) = [e for e in entry_points(group="console_scripts") if e.name == "screwplan"]
    assert ep.value == "screwplan_cli:run"
    assert ep.load() is screwplan_cli.run


def test_help_in_a_subprocess() -> None:
    proc = run_cli("--help")
    assert proc.returncode == EXIT_OK
    for command in ("bench", "plan", "track", "analyze"):
        assert command in proc.stdout
    assert "Exit codes" in proc.stdout


def test_bad_scenario_exits_2_without_traceback(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(BROKEN, encoding="utf-8")
    proc = run_cli("plan", str(bad), "-o", str(tmp_path / "out"))
    assert proc.returncode == EXIT_USAGE
    assert "Traceback" not in proc.stderr
    assert str(bad) in proc.stderr
    assert "limits.acceleration_m_per_s2" in proc.stderr
    assert "did you mean" in proc.stderr
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    "argv",
    [
        ["plan", "no/such/file.toml"],
        ["bench", "no/such/file.toml"],
        ["analyze", "no/such/file.toml"],
        ["frobnicate"],
        ["plan"],
        ["plan", str(FAST), "--rate", "-5"],
        ["analyze", str(FAST), "--resolution", "2"],
    ],
    ids=[
        "plan-missing",
        "bench-missing",
        "analyze-missing",
        "unknown-command",
        "no-scenario",
        "negative-rate",
        "tiny-grid",
    ],
)
def test_bad_input_exits_2(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    assert main(argv) == EXIT_USAGE
    err = capsys.readouterr().err
    assert err
    if "file.toml" in " ".join(argv):
        assert "no/such/file.toml" in err and "cannot read" in err
    for flag in ("--rate", "--resolution"):
        if flag in argv:
            assert flag in err


def test_output_that_is_a_file_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["plan", str(FAST), "-o", str(blocker)]) == EXIT_USAGE
    assert "-o" in capsys.readouterr().err


def test_plan_writes_setpoints_and_plots(tmp_path: Path) -> None:
    out = tmp_path / "plan"
    assert main(["plan", str(FAST), "-o", str(out), "--rate", "100"]) == EXIT_OK
    for name in (*SETPOINT_FILES, "motors.png", "margins.png", "path.png", "robot.png"):
        assert (out / name).stat().st_size > 0, name
    doc = json.loads((out / "plan.json").read_text())
    assert doc["status"] == "ok" and doc["duration_s"] > 0
    assert doc["speed_ratio"] <= 1 + 1e-3 and doc["acceleration_ratio"] <= 1 + 1e-3
    assert doc["peak_speed_m_per_s"] <= doc["speed_limit_m_per_s"] * (1 + 1e-3)
    names = ["foot1_x", "foot1_y", "foot2_x", "foot2_y", "foot3_x", "foot3_y"]
    assert doc["trajectory"]["joint_names"] == names
    assert doc["trajectory"]["robot"] == "tsai_tahmasebi" and doc["trajectory"]["rate_hz"] == 100
    _unit_rule(doc)
    loaded = Trajectory.from_npz(out / "trajectory.npz")
    assert loaded.metadata["scenario"] == doc["name"] and loaded.joint_names == tuple(names)
    jt = json.loads((out / "joint_trajectory.json").read_text())
    assert jt["joint_names"] == names
    np.testing.assert_array_equal([p["positions"] for p in jt["points"]], loaded.samples.q)
    with (out / "trajectory.csv").open() as f:
        rows = list(csv.reader(f))
    header, body = rows[0], np.array(rows[1:], dtype=float)
    assert header[0] == "t_s"
    t = body[:, 0]
    np.testing.assert_allclose(np.diff(t)[:-1], 0.01, atol=1e-9)  # 100 Hz, then the end time
    assert 0 < t[-1] - t[-2] <= 0.01 + 1e-9
    assert t[-1] == pytest.approx(doc["duration_s"], abs=1e-9)
    with np.load(out / "trajectory.npz") as data:
        assert len(data.files) > 0


def test_track_writes_the_closed_loop_run(tmp_path: Path) -> None:
    out = tmp_path / "track"
    assert main(["track", str(FAST), "-o", str(out), "--quick"]) == EXIT_OK
    for name in (*SETPOINT_FILES, "tracking.npz", "tracking.png", "motors.png", "track.json"):
        assert (out / name).stat().st_size > 0, name
    doc = json.loads((out / "track.json").read_text())
    assert doc["tracking_error_max_m"] is not None and doc["tracking_error_max_m"] < 0.01
    assert doc["tick_median_us"] > 0
    _unit_rule(doc)
    with np.load(out / "tracking.npz", allow_pickle=False) as data:
        n_ticks = len(data["tick_times"])
        assert data["q"].shape == (n_ticks + 1, 6)
        assert np.all(np.isfinite(data["position_error"]))
        for key, shape in (
            ("commands", (n_ticks, 6)),
            ("measured_position", (n_ticks, 3)),
            ("measured_quaternion", (n_ticks, 4)),
            ("target_position", (n_ticks, 3)),
            ("target_quaternion", (n_ticks, 4)),
            ("status", (n_ticks,)),
            ("solver_status", (n_ticks,)),
            ("n_active", (n_ticks,)),
            ("active_rows", (n_ticks,)),
            ("inverse_margins", (n_ticks + 1, 3)),
        ):
            assert data[key].shape == shape, key
        # the commands drive the true motors (no lag in this scenario): q_{k+1} = q_k + dt u_k
        dt = float(np.diff(data["times"])[0])
        np.testing.assert_allclose(np.diff(data["q"], axis=0), dt * data["commands"], atol=1e-12)
        # the log's statuses are the simulator's counts; active rows are counted by n_active
        counts = dict(zip(*np.unique(data["status"], return_counts=True), strict=True))
        assert {k: int(v) for k, v in counts.items()} == doc["controller_statuses"]
        n_named = [len(r.split(",")) if r else 0 for r in data["active_rows"].tolist()]
        assert np.all(np.array(n_named) <= data["n_active"])
        assert data["n_active"].sum() > 0  # the tracking run does touch its limits
        # the measured pose is the true pose at the tick (no noise in this scenario)
        np.testing.assert_allclose(data["measured_position"], data["position"][:-1], atol=1e-15)
        assert json.loads(str(data["metadata"]))["joint_names"][0] == "foot1_x"


def test_analyze_writes_maps(tmp_path: Path) -> None:
    out = tmp_path / "analyze"
    assert main(["analyze", str(FAST), "-o", str(out), "--resolution", "21"]) == EXIT_OK
    doc = json.loads((out / "analysis.json").read_text())
    _unit_rule(doc)
    assert set(doc["maps"]) == {"tilt", "height_tilt", "xy"}
    for m in doc["maps"].values():
        assert m["grid"] == [21, 21]
        assert 0 < m["free_fraction"] <= m["reachable_fraction"] <= 1
    # the Tsai-Tahmasebi margins do not change on the x-y slice: only its reach is drawn
    assert doc["maps"]["xy"]["margins_vary"] is False
    assert "xy_reachable.png" in doc["files"] and "xy_margins.png" not in doc["files"]
    assert {"tilt_margins.png", "height_tilt_margins.png"} <= set(doc["files"])
    for name in doc["files"]:
        assert (out / name).stat().st_size > 0, name
    with np.load(out / "analysis.npz") as data:
        for name in doc["maps"]:
            free, inv = data[f"{name}_free"], data[f"{name}_inverse_margin"]
            # free cells hold the margin bounds (independently of the command's mask logic)
            assert np.all(inv[free] >= 0.2)
            assert np.all(data[f"{name}_forward_margin"][free] >= 0.05)
        np.testing.assert_allclose(np.ptp(data["tilt_tilt_x"]), np.radians(90.0))


def test_analyze_a_three_rps_robot_has_no_xy_slice(tmp_path: Path) -> None:
    out = tmp_path / "analyze"
    scenario = scenarios_dir() / "three_rps_tilt.toml"
    assert main(["analyze", str(scenario), "-o", str(out), "--resolution", "11"]) == EXIT_OK
    doc = json.loads((out / "analysis.json").read_text())
    assert set(doc["maps"]) == {"tilt", "height_tilt"}
    assert doc["files"] == ["analysis.npz", "tilt_margins.png", "height_tilt_margins.png"]


def test_bench_on_one_scenario(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "bench"
    assert main(["bench", str(FAST), "-o", str(out)]) == EXIT_OK
    printed = capsys.readouterr().out
    assert "machining-circle" in printed and "report" in printed
    doc = json.loads((out / "report.json").read_text())
    (result,) = doc["scenarios"]
    assert result["status"] == "ok"
    assert result["tracking_error_max_m"] is not None
    assert result["min_inverse_margin"] >= result["inverse_margin_bound"]
    md = (out / "report.md").read_text()
    assert "| machining-circle | ok |" in md
    assert (out / "summary.png").stat().st_size > 0
    for f in result["files"]:
        assert (out / f).is_file(), f


def test_bench_tracks_the_payload_scenario_and_reports_its_forces(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The payload scenario's force limit is held by the plan and by the controller: bench
    plans, times and tracks it and reports the peak forces of both against the limit."""
    payload = scenarios_dir() / "payload_lift.toml"
    out = tmp_path / "bench"
    assert main(["bench", str(payload), "-o", str(out), "--no-plots"]) == EXIT_OK
    printed = capsys.readouterr().out
    assert "closed loop not run" not in printed and "loop" in printed
    (result,) = json.loads((out / "report.json").read_text())["scenarios"]
    assert result["status"] == "ok" and result["tracking_error_max_m"] is not None
    assert result["peak_force_n"] is not None and result["force_ratio"] > 0.99
    assert 0.99 < result["closed_loop_force_ratio"] <= 1 + 1e-6
    assert not result["violations"]


def test_planning_failure_exits_1_with_the_reason(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    def refuse(scenario, model=None):
        raise InfeasibleProblemError("Infeasible_Problem_Detected", ["acceleration[2]"])

    monkeypatch.setattr(pipeline_module, "plan_scenario", refuse)
    assert main(["plan", str(FAST), "-o", str(tmp_path / "p")]) == EXIT_FAILED
    err = capsys.readouterr().err
    assert "Infeasible_Problem_Detected" in err and "acceleration[2]" in err
    assert "Traceback" not in err
    # bench records the failure, still writes its report, and exits 1
    out = tmp_path / "b"
    assert main(["bench", str(FAST), "-o", str(out), "--no-plots"]) == EXIT_FAILED
    (result,) = json.loads((out / "report.json").read_text())["scenarios"]
    assert result["status"] == "failed" and "acceleration[2]" in result["reason"]
    assert "## Failures" in (out / "report.md").read_text()


def test_plotting_stays_out_of_the_core() -> None:
    code = (
        "import sys; import screwkin, screwkin.manipulators, planner, planner.app.cli, "
        "planner.app.pipeline, planner.app.report, planner.app.scenario; "
        "print(sorted(m for m in ('matplotlib', 'rich') if m in sys.modules))"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True
    )
    assert proc.stdout.strip() == "[]"


def test_list_names_every_shipped_scenario(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["list"]) == EXIT_OK
    out = capsys.readouterr().out
    for path in scenarios_dir().glob("*.toml"):
        assert path.name in out


@pytest.mark.parametrize(
    ("file", "old", "new", "key"),
    [
        (
            "pick_and_place.toml",
            "[planner]",
            "[bounds]\nspherical_cone_deg = 5\n\n[planner]",
            "task.start",
        ),
        (
            "machining_circle.toml",
            "[limits]\n",
            "[limits]\njerk_m_per_s3 = 10\n",
            "limits.jerk_m_per_s3",
        ),
        (
            "pick_and_place.toml",
            "goal = { position_m = [0.06, 0.03, 0.17], rotvec_deg = [0.0, 0.0, 30.0] }",
            "goal = { position_m = [-0.06, -0.02, 0.17], rotvec_deg = [0.0, 0.0, 0.0] }",
            "task.goal",
        ),
    ],
    ids=["start-outside-the-cone", "jerk-on-a-fixed-path", "goal-equals-start"],
)
def test_scenarios_the_planner_would_refuse_exit_2_naming_the_key(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], file: str, old: str, new: str, key: str
) -> None:
    text = (scenarios_dir() / file).read_text(encoding="utf-8")
    assert old in text
    path = tmp_path / file
    path.write_text(text.replace(old, new, 1), encoding="utf-8")
    assert (
        main(["plan", str(path), "-o", str(tmp_path / "out"), "--quick", "--no-plots"])
        == EXIT_USAGE
    )
    err = capsys.readouterr().err
    assert f"{path}: {key}: " in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()


def test_json_reports_clean_nested_non_finite_and_numpy_values(tmp_path: Path) -> None:
    from planner.app.report import ScenarioResult, write_json

    extra = {
        "options": {"bound": float("inf"), "values": np.array([1.0, np.nan]), "n": np.int64(3)}
    }
    r = ScenarioResult("a", "a.toml", "tsai_tahmasebi", "fixed_path", duration_s=float("nan"))
    doc = json.loads(write_json([r], tmp_path / "report.json", extra=extra).read_text())
    assert doc["options"] == {"bound": None, "values": [1.0, None], "n": 3}
    assert doc["scenarios"][0]["duration_s"] is None
    from planner.app.report import dump_json, jsonable

    nested = {"a": [(np.float64(np.inf), 2.5)], "b": {"c": np.zeros(2)}}
    assert jsonable(nested) == {"a": [[None, 2.5]], "b": {"c": [0.0, 0.0]}}
    assert json.loads(dump_json(nested, tmp_path / "x.json").read_text()) == jsonable(nested)


# --------------------------------------------------------------------------- polish


def test_scenario_names_are_accepted(tmp_path: Path) -> None:
    """The file stem that `screwplan list` prints, and the [scenario] name, both work."""
    from planner.app.cli import scenario_path

    assert scenario_path(Path("machining_circle")) == FAST
    assert scenario_path(Path("machining-circle")) == FAST
    assert scenario_path(FAST) == FAST
    out = tmp_path / "by-name"
    assert main(["plan", "machining_circle", "-o", str(out), "--quick", "--no-plots"]) == EXIT_OK
    assert json.loads((out / "plan.json").read_text())["file"] == str(FAST)


def test_unknown_scenario_name_lists_the_shipped_ones(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["plan", "no_such_scenario"]) == EXIT_USAGE
    err = capsys.readouterr().err
    assert "no_such_scenario" in err and "pick_and_place" in err


def test_version(capsys: pytest.CaptureFixture[str]) -> None:
    from importlib.metadata import version

    assert main(["--version"]) == EXIT_OK
    assert capsys.readouterr().out.strip() == f"screwplan {version('screwplan')}"


def test_export_c_writes_the_c_files(tmp_path: Path) -> None:
    out = tmp_path / "c"
    assert main(["export-c", "pick_and_place", "-o", str(out)]) == EXIT_OK
    for name in ("tsai_tahmasebi.c", "tsai_tahmasebi.h", "main.c"):
        assert (out / name).stat().st_size > 0, name
    assert "tsai_tahmasebi_margin_gradients" in (out / "tsai_tahmasebi.h").read_text()


def test_summary_table_reads_at_80_columns() -> None:
    """Rendered 80 columns wide, no cell is cut (no ellipsis) and every figure is there."""
    from rich.console import Console

    from planner.app.report import ScenarioResult, summary_table

    r = ScenarioResult(
        name="bend-around-singularity",
        file="x.toml",
        robot="tsai_tahmasebi",
        task="waypoints",
        duration_s=1.234,
        solve_time_s=12.345,
        peak_speed_m_per_s=0.5999,
        speed_limit_m_per_s=0.6,
        speed_ratio=0.9998,
        peak_acceleration_m_per_s2=5.99,
        acceleration_limit_m_per_s2=6.0,
        acceleration_ratio=0.998,
        min_inverse_margin=0.213,
        inverse_margin_bound=0.2,
        min_forward_margin=0.0512,
        forward_margin_bound=0.05,
        tracking_error_max_m=0.000912,
        tracking_error_rms_m=0.00031,
        tick_median_us=123.0,
        tick_p99_us=1310.0,
    )
    failed = ScenarioResult(name="pick-and-place", file="y", robot="t", task="p", status="failed")
    console = Console(width=80, record=True, color_system=None)
    console.print(summary_table([r, failed]))
    text = console.export_text()
    assert max(len(line) for line in text.splitlines()) <= 80
    assert "…" not in text
    for figure in ("1.234", "12.345", "0.6/0.6", "5.99/6", "100%", "0.213≥0.20", "0.051≥0.05"):
        assert figure in text, figure
    for figure in ("0.912", "0.31", "123", "1310", "failed", "bend-around-si"):
        assert figure in text, figure


def test_plan_animate_writes_a_gif(tmp_path: Path) -> None:
    from PIL import Image

    out = tmp_path / "anim"
    assert main(["plan", str(FAST), "-o", str(out), "--quick", "--animate", "3"]) == EXIT_OK
    with Image.open(out / "animation.gif") as gif:
        assert gif.n_frames == 3
    assert "animation.gif" in json.loads((out / "plan.json").read_text())["files"]


def test_the_closed_loop_holds_the_scenario_bounds() -> None:
    """The controller gets every bound of the scenario (the 3-RPS scenario's height and tilt,
    and a platform speed), as rows of its QP, not only through the plan it follows."""
    scenario = load_scenario(scenarios_dir() / "three_rps_tilt.toml")
    assert pipeline_module.closed_loop_bounds(scenario) == scenario.bounds
    ctrl = pipeline_module.controller_for(scenario, scenario.build_model())
    assert {"height_min", "height_max", "tilt"} <= set(ctrl.rows.labels)
    from dataclasses import replace

    from planner import PlatformBounds

    fast = replace(scenario, bounds=PlatformBounds(z_max=0.4, speed_max=0.2))
    ctrl = pipeline_module.controller_for(fast, fast.build_model())
    assert "platform_speed" in ctrl.limit_set.labels() and "height_max" in ctrl.rows.labels
