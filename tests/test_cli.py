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
from planner.app.scenario import scenarios_dir

# The fastest shipped scenario (a fixed path: TOPP timing, no IPOPT) drives the command tests.
FAST = scenarios_dir() / "machining_circle.toml"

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
    (ep,) = [e for e in entry_points(group="console_scripts") if e.name == "screwplan"]
    assert ep.value == "planner.app.cli:main"
    assert ep.load() is main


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
    for name in ("trajectory.csv", "trajectory.npz", "motors.png", "margins.png", "path.png"):
        assert (out / name).stat().st_size > 0, name
    doc = json.loads((out / "plan.json").read_text())
    assert doc["status"] == "ok" and doc["duration_s"] > 0
    assert doc["speed_ratio"] <= 1 + 1e-3 and doc["acceleration_ratio"] <= 1 + 1e-3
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
    for name in ("tracking.npz", "tracking.png", "motors.png", "track.json"):
        assert (out / name).stat().st_size > 0, name
    doc = json.loads((out / "track.json").read_text())
    assert doc["tracking_error_max_m"] is not None and doc["tracking_error_max_m"] < 0.01
    assert doc["tick_median_us"] > 0
    with np.load(out / "tracking.npz") as data:
        assert data["q"].shape[1] == 6
        assert np.all(np.isfinite(data["position_error"]))


def test_analyze_writes_maps(tmp_path: Path) -> None:
    out = tmp_path / "analyze"
    assert main(["analyze", str(FAST), "-o", str(out), "--resolution", "21"]) == EXIT_OK
    doc = json.loads((out / "analysis.json").read_text())
    assert doc["grid"] == [21, 21]
    assert 0 < doc["free_fraction"] <= doc["reachable_fraction"] <= 1
    for name in doc["files"]:
        assert (out / name).stat().st_size > 0, name
    with np.load(out / "analysis.npz") as data:
        free, inv = data["free"], data["inverse_margin"]
        # free cells hold the margin bound (checked independently of the command's mask logic)
        assert np.all(inv[free] >= 0.2)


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


def test_planning_failure_exits_1_with_the_reason(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    def refuse(scenario, model=None):
        raise InfeasibleProblemError("Infeasible_Problem_Detected", ["qddot[2]"])

    monkeypatch.setattr(pipeline_module, "plan_scenario", refuse)
    assert main(["plan", str(FAST), "-o", str(tmp_path / "p")]) == EXIT_FAILED
    err = capsys.readouterr().err
    assert "Infeasible_Problem_Detected" in err and "qddot[2]" in err and "Traceback" not in err
    # bench records the failure, still writes its report, and exits 1
    out = tmp_path / "b"
    assert main(["bench", str(FAST), "-o", str(out), "--no-plots"]) == EXIT_FAILED
    (result,) = json.loads((out / "report.json").read_text())["scenarios"]
    assert result["status"] == "failed" and "qddot[2]" in result["reason"]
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
