"""Hardening: bounded sizes, atomic outputs, exit codes, read-only values, inputs.

Each test is a regression test of a case found by the adversarial review: it fails on the code
before the fix.
"""

from __future__ import annotations

import csv
import errno
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from planner.app import atomic
from planner.app._cli_common import slug, unique_slugs
from planner.app.cli import EXIT_FAILED, EXIT_OK, EXIT_USAGE, main
from planner.app.scenario import load_scenario, scenarios_dir
from planner.errors import InvalidArgumentError, ScenarioError
from planner.sizes import check_allocation, check_count
from screwkin import Pose
from screwkin.errors import InvalidInputError

FAST = scenarios_dir() / "machining_circle.toml"
P2P = scenarios_dir() / "pick_and_place.toml"


def _variant(tmp_path: Path, base: Path, old: str, new: str, name: str = "v.toml") -> Path:
    text = base.read_text()
    assert old in text
    path = tmp_path / name
    path.write_text(text.replace(old, new))
    return path


def _cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    root = Path(__file__).resolve().parents[1]
    env = dict(os.environ, PYTHONPATH=str(root))
    return subprocess.run(
        [sys.executable, "-m", "planner.app.cli", *args],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
        cwd=cwd or root,
        env=env,
    )


# --------------------------------------------------------------------------------------------
# read-only value objects, input types


def test_pose_arrays_are_read_only_and_owned() -> None:
    p = np.array([0.0, 0.0, 0.2])
    pose = Pose(p, np.eye(3))
    with pytest.raises(ValueError, match="read-only"):
        pose.position[2] = np.nan
    with pytest.raises(ValueError, match="read-only"):
        pose.rotation[0, 0] = 2.0
    p[2] = np.nan  # the caller's array is not the pose's
    assert pose.position[2] == 0.2
    batch = Pose(np.zeros((4, 3)), np.broadcast_to(np.eye(3), (4, 3, 3)).copy())
    with pytest.raises(ValueError, match="read-only"):
        batch.position[1, 2] = np.nan
    with pytest.raises(ValueError, match="read-only"):
        batch[1].position[0] = 1.0


def test_scenario_pose_specs_and_limits_are_read_only() -> None:
    s = load_scenario(P2P)
    pose = s.task.goal.to_pose()
    with pytest.raises(ValueError, match="read-only"):
        pose.position[2] = np.nan
    with pytest.raises(ValueError, match="read-only"):
        s.limits.velocity[0] = np.nan


def test_pose_spec_arrays_are_read_only_copies() -> None:
    from planner.app.robots import PoseSpec

    s = load_scenario(P2P)
    goal = s.task.goal
    assert isinstance(goal, PoseSpec)
    for arr in (goal.position, goal.rotvec):
        with pytest.raises(ValueError, match="read-only"):
            arr[0] = np.nan
    p = np.array([0.0, 0.0, 0.2])
    spec = PoseSpec(p, np.zeros(3))
    p[2] = np.nan  # the caller's array is not the spec's
    assert spec.position[2] == 0.2 and spec.to_pose().position[2] == 0.2
    for bad in ([0.0, 0.0], [0.0, np.nan, 0.2], [1j, 0.0, 0.0], "abc"):
        with pytest.raises(InvalidArgumentError, match=r"PoseSpec\.position"):
            PoseSpec(bad, np.zeros(3))


def test_foot_disk_center_cannot_change_after_validation() -> None:
    from planner.limits import FootDisk

    c = np.array([0.01, 0.02])
    disk = FootDisk(c, 0.05)
    c[0] = np.nan
    assert disk.center == (0.01, 0.02)
    assert float(disk.excess(np.array([0.01, 0.02]))) == -1.0


def test_trajectory_arrays_are_read_only() -> None:
    from planner.trajectory.result import KnotTrajectory
    from screwkin.manipulators import TsaiTahmasebi

    model = TsaiTahmasebi.symmetric()
    poses = Pose(np.array([[0.0, 0.0, 0.17], [0.01, 0.0, 0.18]]), np.stack([np.eye(3)] * 2))
    twists = np.zeros((2, 6))
    traj = KnotTrajectory(model, [0.0, 1.0], poses, twists, np.zeros((2, 6)))
    twists[0, 3] = 5.0  # the caller's array is not the trajectory's
    assert traj.knot_twists[0, 3] == 0.0
    for arr in (traj.knot_twists, traj.knot_twist_rates, traj.knot_poses.position):
        with pytest.raises(ValueError, match="read-only"):
            arr[0, 0] = np.nan
    before = traj.sample([0.5]).q.copy()
    smp = traj.sample([0.0, 0.5, 1.0])
    for name in ("times", "q", "qdot", "qddot", "twists", "inverse_margins", "forward_margin"):
        arr = getattr(smp, name)
        with pytest.raises(ValueError, match="read-only"):
            arr[(0,) * arr.ndim] = np.nan
    np.testing.assert_array_equal(traj.sample([0.5]).q, before)
    assert traj.knot_times.flags.writeable  # a copy, the caller's to change


def test_complex_positions_are_refused_not_truncated() -> None:
    with pytest.raises(InvalidInputError, match="complex"):
        Pose(np.array([0.0, 0.0, 0.2 + 1e-3j]), np.eye(3))
    with pytest.raises(InvalidInputError, match="complex"):
        Pose.from_rotvec([0.0, 0.0, 0.2], [0.0, 1j, 0.0])


def test_singularity_margin_takes_numpy_scalars() -> None:
    from planner.limits import SingularityMargin

    m = SingularityMargin(np.float32(0.2), np.float64(0.05))
    assert m.inverse == pytest.approx(0.2) and m.forward == pytest.approx(0.05)


# --------------------------------------------------------------------------------------------
# size bounds (function level)


def test_check_count_and_allocation_name_the_bound() -> None:
    assert check_count("knots", 1e3, low=4, high=2000) == 1000
    with pytest.raises(InvalidArgumentError, match=r"knots.*\[4, 2000\]"):
        check_count("knots", 10**8, low=4, high=2000)
    with pytest.raises(InvalidArgumentError, match="integer"):
        check_count("knots", 2.5, low=4, high=2000)
    with pytest.raises(InvalidArgumentError, match="memory budget"):
        check_allocation("dt", 1e12, 100)


def test_time_optimal_gridpoints_bounded() -> None:
    from planner.limits import MotorLimits
    from planner.topp.toppath import time_optimal_along_path

    with pytest.raises(InvalidArgumentError, match="gridpoints"):
        time_optimal_along_path(None, [], MotorLimits(velocity=1.0, acceleration=1.0), None, 10**7)


def test_simulate_tiny_dt_is_refused_before_allocating() -> None:
    from planner.control.simulate import simulate

    controller = SimpleNamespace(dt=1e-12)
    target = Pose(np.array([0.0, 0.0, 0.2]), np.eye(3))
    with pytest.raises(InvalidArgumentError, match=r"duration / dt.*bound"):
        simulate(None, controller, target, duration=1.0, pose0=target)


def test_plan_trajectory_knots_bounded() -> None:
    from planner.trajopt.plan import plan_trajectory

    with pytest.raises(InvalidArgumentError, match=r"knots.*2000"):
        plan_trajectory(None, None, None, None, knots=100_000_000)


# --------------------------------------------------------------------------------------------
# scenario keys: bounds and load checks (exit 2 naming the key)


@pytest.mark.parametrize(
    ("base", "old", "new", "key"),
    [
        (P2P, "knots = 30", "knots = 100000000", "planner.knots"),
        (FAST, "samples = 150", "samples = 1000000000", "task.path.samples"),
        (FAST, "samples = 150", "samples = 1180591620717411303424", "task.path.samples"),
        (FAST, "samples = 150", "samples = 1e9", "task.path.samples"),
        (P2P, "rate_hz = 500", "rate_hz = 500\nsettle_s = 1e6", "controller.settle_s"),
        (P2P, 'solver = "osqp"', 'solver = "cvxopt"', "controller.solver"),
        (P2P, "rate_hz = 500", "rate_hz = 500\ntracking_tolerance_m = 0", "tracking_tolerance"),
        (P2P, "[0.06, 0.03, 0.17]", "[0.06, 0.03, -0.17]", "task.goal"),
        (P2P, "[-0.06, -0.02, 0.17]", "[-0.06, -0.02, -0.17]", "task.start"),
    ],
)
def test_bad_scenario_keys_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], base: Path, old: str, new: str, key: str
) -> None:
    path = _variant(tmp_path, base, old, new)
    if key == "controller.solver":
        import importlib.util

        if importlib.util.find_spec("cvxopt") is not None:
            pytest.skip("cvxopt is installed here")
    with pytest.raises(ScenarioError, match=key.replace(".", r"\.")):
        load_scenario(path)
    assert main(["plan", str(path), "-o", str(tmp_path / "out"), "--no-plots"]) == EXIT_USAGE
    err = capsys.readouterr().err
    assert key in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_rate_flag_bounded(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["plan", str(FAST), "--rate", "1e9", "-o", str(tmp_path), "--no-plots"])
    assert code == EXIT_USAGE
    assert "--rate" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())  # refused before any work or output


def test_solver_check_runs_at_load_for_an_installed_one(tmp_path: Path) -> None:
    path = _variant(tmp_path, P2P, 'solver = "osqp"', 'solver = "daqp"')
    import importlib.util

    if importlib.util.find_spec("daqp") is None:
        with pytest.raises(ScenarioError, match=r"controller\.solver"):
            load_scenario(path)
    else:
        assert load_scenario(path).controller.solver == "daqp"


# --------------------------------------------------------------------------------------------
# output names


def test_slug_never_leaves_the_folder() -> None:
    for name in ("..", ".", "../../etc", "/abs/path", "a/../../b", "...", "", "  "):
        s = slug(name)
        assert s and "/" not in s and s not in (".", "..") and not s.startswith(".")
        assert Path(s).name == s
    assert unique_slugs(["a", "a", "A", "b", "a-2"]) == ["a", "a-2", "A-3", "b", "a-2-2"]


def test_output_set_refuses_names_outside(tmp_path: Path) -> None:
    with atomic.OutputSet(tmp_path) as staged:
        with pytest.raises(ValueError, match="inside"):
            staged.path("../x")
        staged.path("ok.txt").write_text("1")
    assert (tmp_path / "ok.txt").read_text() == "1"
    assert [p.name for p in tmp_path.iterdir()] == ["ok.txt"]  # no staging folder left


# --------------------------------------------------------------------------------------------
# atomic outputs and the environment (exit 2, one line)


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in folder.rglob("*") if p.is_file()}


def test_full_disk_leaves_previous_outputs(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    assert main(["plan", str(FAST), "--quick", "--no-plots", "-o", str(out)]) == EXIT_OK
    before = _snapshot(out)
    capsys.readouterr()

    from planner.trajectory import result

    def full(*args: object, **kwargs: object) -> None:
        raise OSError(errno.ENOSPC, "No space left on device", "trajectory.npz")

    monkeypatch.setattr(result.KnotTrajectory, "to_npz", full, raising=False)
    monkeypatch.setattr(result.PathTrajectory, "to_npz", full, raising=False)
    code = main(["plan", str(FAST), "--quick", "--no-plots", "-o", str(out)])
    err = capsys.readouterr().err
    assert code == EXIT_USAGE
    assert "no space left" in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1
    assert _snapshot(out) == before  # old outputs complete, nothing half-written, no staging


def test_unwritable_output_folder_exits_2_before_planning(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from planner.app import pipeline

    def denied(*args: object, **kwargs: object) -> str:
        raise PermissionError(errno.EACCES, "Permission denied", str(tmp_path))

    def no_planning(*args: object, **kwargs: object) -> None:
        raise AssertionError("planned although the outputs cannot be written")

    monkeypatch.setattr(atomic.tempfile, "mkdtemp", denied)
    monkeypatch.setattr(pipeline, "plan_scenario", no_planning)
    for command in ("plan", "track", "bench"):
        code = main([command, str(FAST), "--quick", "--no-plots", "-o", str(tmp_path)])
        err = capsys.readouterr().err
        assert code == EXIT_USAGE, command
        assert "Permission denied" in err and len(err.strip().splitlines()) == 1


def test_unwritable_output_folder_in_a_subprocess(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    proc = _cli("plan", str(FAST), "--quick", "-o", str(blocker / "sub"))
    assert proc.returncode == EXIT_USAGE
    assert "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


#: Exit statuses of a run that got SIGINT: done before it arrived, 130 from the command's own
#: handler, or killed by the signal when it arrives after ``main`` returned (interpreter exit).
INTERRUPTED_OR_DONE = (EXIT_OK, 130, -signal.SIGINT)


def _interrupt_once_started(proc: subprocess.Popen[str], out: Path, delay: float) -> None:
    """SIGINT ``delay`` s after the command opened its output set (its staging folder appeared)
    or ended: an interrupt while Python still imports the packages is outside the contract."""
    while proc.poll() is None and not list(out.glob(".screwplan-staging-*")):
        time.sleep(0.02)
    time.sleep(delay)
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)


def _consistent_plan_folder(out: Path) -> None:
    """Every file plan.json lists is there, complete: the CSV has as many rows as the NPZ."""
    doc = json.loads((out / "plan.json").read_text())
    for name in doc["files"]:
        assert (out / name).is_file(), name
    with np.load(out / "trajectory.npz") as npz:
        n = len(npz["t"]) if "t" in npz else len(next(iter(npz.values())))
    with (out / "trajectory.csv").open() as fh:
        rows = list(csv.reader(fh))
    data_rows = [r for r in rows if r and not r[0].startswith("#")]
    assert len(data_rows) - 1 == n
    assert not [p for p in out.iterdir() if p.name.startswith(".screwplan")]


#: The outputs of ``plan`` that differ between a ``--rate 50`` run and a default one.
_RUN_DEPENDENT = frozenset({"plan.json", "trajectory.csv", "trajectory.npz"})


@pytest.mark.parametrize("delay", [0.0, 0.3, 1.0, 3.0])
def test_sigint_during_plan_leaves_a_consistent_folder(tmp_path: Path, delay: float) -> None:
    out = tmp_path / "out"
    assert _cli("plan", str(FAST), "--quick", "--rate", "50", "-o", str(out)).returncode == 0
    old = _snapshot(out)
    root = Path(__file__).resolve().parents[1]
    proc = subprocess.Popen(
        [sys.executable, "-m", "planner.app.cli", "plan", str(FAST), "--quick", "-o", str(out)],
        cwd=root,
        env=dict(os.environ, PYTHONPATH=str(root)),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    _interrupt_once_started(proc, out, delay)  # anywhere in the run: the assertions hold
    _, stderr = proc.communicate(timeout=300)
    assert "Traceback" not in stderr
    assert proc.returncode in INTERRUPTED_OR_DONE
    _consistent_plan_folder(out)
    now = _snapshot(out)
    changed = {name for name in now if now[name] != old.get(name)}
    if proc.returncode == 0:
        assert changed  # the new set (another rate) replaced the old one
    # Exit 130 says the run was interrupted, not that nothing was written: a SIGINT that lands
    # during the commit is held back until the set is in place (planner.app.atomic) and then
    # ends the run, so either set may be there (under load that window is seconds long). What
    # may never be there is a mix: either nothing changed, or every file that differs between
    # the two runs (the rate-50 CSV and NPZ, and plan.json with its solve time) changed, and
    # the CSV matches the NPZ (_consistent_plan_folder).
    assert not changed or changed >= _RUN_DEPENDENT, changed


@pytest.mark.parametrize("delay", [0.0, 2.0])
def test_sigint_during_bench_leaves_reports_matching_plots(tmp_path: Path, delay: float) -> None:
    out = tmp_path / "out"
    args = ["bench", str(FAST), str(FAST), "--quick", "--no-track", "-o", str(out)]
    assert _cli(*args).returncode == 0
    old = _snapshot(out)
    report = json.loads((out / "report.json").read_text())
    assert [s["name"] for s in report["scenarios"]] == ["machining-circle"] * 2
    assert {f.split("/")[0] for s in report["scenarios"] for f in s["files"]} == {
        "machining-circle",
        "machining-circle-2",
    }
    root = Path(__file__).resolve().parents[1]
    proc = subprocess.Popen(
        [sys.executable, "-m", "planner.app.cli", *args],
        cwd=root,
        env=dict(os.environ, PYTHONPATH=str(root)),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    _interrupt_once_started(proc, out, delay)
    _, stderr = proc.communicate(timeout=300)
    assert "Traceback" not in stderr and proc.returncode in INTERRUPTED_OR_DONE
    now = _snapshot(out)
    if proc.returncode == 130:
        assert now == old
    report = json.loads((out / "report.json").read_text())
    for s in report["scenarios"]:
        for f in s["files"]:
            assert (out / f).is_file()
    assert not [p for p in out.iterdir() if p.name.startswith(".screwplan")]


# --------------------------------------------------------------------------------------------
# track: the tracking tolerance


def test_track_exits_1_above_the_tracking_tolerance(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    strict = _variant(tmp_path, FAST, "rate_hz = 500", "rate_hz = 500\ntracking_tolerance_m = 1e-9")
    code = main(["track", str(strict), "--quick", "--no-plots", "-o", str(tmp_path / "a")])
    assert code == EXIT_FAILED
    assert "tracking_tolerance_m" in capsys.readouterr().err
    assert (tmp_path / "a" / "track.json").is_file()  # the outputs are still written
    code = main(["track", str(FAST), "--quick", "--no-plots", "-o", str(tmp_path / "b")])
    assert code == EXIT_OK  # the default (1 cm) holds for a shipped scenario


# --------------------------------------------------------------------------------------------
# sweep: environment and resume files


SWEEP = """
[sweep]
name = "tiny"
seed = 3
batch_size = 2

[sampling]
method = "grid"

[design]
motor_travel_m = 0.45

[parameters.platform_radius_m]
values = [0.08, 0.10]

[parameters.limb_length_m]
values = [0.25]

[regions.work]
x_m = [-0.05, 0.05]
y_m = [-0.05, 0.05]
z_m = [0.12, 0.2]
points = [3, 3, 2]

[[scores]]
name = "volume"
kind = "reachable_volume"
region = "work"
"""


def _sweep_file(tmp_path: Path) -> Path:
    path = tmp_path / "tiny.toml"
    path.write_text(SWEEP)
    return path


def test_bad_scheduler_address_exits_2(tmp_path: Path) -> None:
    pytest.importorskip("distributed")
    sweep = _sweep_file(tmp_path)
    proc = _cli("sweep", str(sweep), "--scheduler", "not-an-address", "-o", str(tmp_path / "o"))
    assert proc.returncode == EXIT_USAGE, proc.stderr
    assert "Traceback" not in proc.stderr and "scheduler" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


def test_corrupted_resume_cells_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from planner.app.sweep_runner import RESULTS_CSV

    out = tmp_path / "o"
    args = ["sweep", str(_sweep_file(tmp_path)), "--serial", "--no-plots", "-o", str(out)]
    assert main(args) == EXIT_OK
    results = out / RESULTS_CSV
    rows = list(csv.reader(results.open()))
    header = rows[0]
    for column, bad in (("design_id", "x7"), ("volume", "not-a-number")):
        broken = [list(r) for r in rows]
        broken[1][header.index(column)] = bad
        with results.open("w", newline="") as fh:
            csv.writer(fh).writerows(broken)
        capsys.readouterr()
        assert main(args) == EXIT_USAGE
        err = capsys.readouterr().err
        assert column in err and "line 2" in err and "Traceback" not in err


# --------------------------------------------------------------------------------------------
# a fuzz test over scenario keys: exit 0, 1 or 2, never a traceback

_VALUES = st.one_of(
    st.integers(min_value=-(2**70), max_value=2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0, 1, -1, 1e-300, 1e300, 1e9, 2**63, 0.5, 3]),
    st.text(max_size=5),
    st.booleans(),
    st.lists(st.floats(-1, 1), max_size=4),
)
_KEYS = [
    ("[planner]", "knots"),
    ("[planner]", "duration_s"),
    ("[controller]", "rate_hz"),
    ("[controller]", "settle_s"),
    ("[controller]", "seed"),
    ("[controller]", "tracking_tolerance_m"),
    ("[controller]", "solver"),
    ("[output]", "sample_rate_hz"),
    ("[robot]", "platform_radius_m"),
    ("[robot]", "limb_length_m"),
    ("[limits]", "velocity_m_per_s"),
    ("[limits]", "acceleration_m_per_s2"),
    ("[margin]", "inverse"),
    ("[task]", "kind"),
]


def _toml_value(v: object) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if v != v:
            return "nan"
        if v in (float("inf"), float("-inf")):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return str(v)


@settings(
    max_examples=4 * len(_KEYS),
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(key=st.sampled_from(_KEYS), value=_VALUES)
def test_fuzz_scenario_keys_exit_0_1_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], key: tuple[str, str], value: object
) -> None:
    table, name = key
    lines = []
    for line in FAST.read_text().splitlines():
        if line.split("=")[0].strip() == name and table != "[planner]":
            continue  # replaced below
        lines.append(line)
    text = "\n".join(lines)
    if table not in text:
        text += f"\n{table}\n"
    text = text.replace(table, f"{table}\n{name} = {_toml_value(value)}", 1)
    text = text.replace("samples = 150", "samples = 20")
    path = tmp_path / "fuzz.toml"
    path.write_text(text)
    code = main(["plan", str(path), "--quick", "--no-plots", "-o", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code in (EXIT_OK, EXIT_FAILED, EXIT_USAGE)
    assert "Traceback" not in err
