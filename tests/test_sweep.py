"""Design sweeps: loader, sampling, scores against independent computations, Pareto front
against brute force, serial vs Dask tables, failed designs and resuming."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from planner.app import sweep_runner
from planner.app.sweep import (
    Design,
    build_model,
    evaluate_design,
    load_sweep,
    min_margins,
    pareto_front,
    peak_motor_speed,
    reachable_volume,
    sample_designs,
)
from planner.app.sweep_runner import (
    SweepExecutionError,
    read_table,
    require_distributed,
    run_sweep,
)
from planner.errors import PlannerError, ScenarioError
from screwkin.errors import UnreachablePoseError
from screwkin.manipulators import TsaiTahmasebi
from screwkin.pose import Pose, exp_so3
from screwkin.workspace import cell_widths

SWEEP = """
[sweep]
name = "small"
seed = 3
batch_size = 2

[sampling]
method = "grid"

[design]
motor_travel_m = 0.45

[parameters.platform_radius_m]
values = [0.08, 0.10, 0.12]

[parameters.limb_length_m]
low = 0.22
high = 0.28
points = 2

[regions.work]
x_m = [-0.12, 0.12]
y_m = [-0.12, 0.12]
z_m = [0.06, 0.26]
points = [7, 7, 5]

[regions.zone]
x_m = [-0.03, 0.03]
y_m = [-0.03, 0.03]
z_m = 0.16
points = 3
rotvec_deg = [5.0, 0.0, 0.0]

[[scores]]
name = "volume"
kind = "reachable_volume"
region = "work"

[[scores]]
name = "free"
kind = "free_volume"
region = "work"
margin = { inverse = 0.3, forward = 0.1 }

[[scores]]
name = "zone_inverse"
kind = "min_inverse_margin"
region = "zone"

[[scores]]
kind = "duration"
scenario = "pick_and_place"
samples = 20

[[scores]]
name = "peak"
kind = "peak_motor_speed"
scenario = "pick_and_place"
samples = 20
duration_s = 1.0

[[constraints]]
score = "zone_inverse"
min = 0.1

[pareto]
scores = ["free", "duration", "peak"]
"""


def write(tmp_path: Path, text: str = SWEEP, name: str = "sweep.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def spec(tmp_path_factory: pytest.TempPathFactory):
    return load_sweep(write(tmp_path_factory.mktemp("spec")))


def with_bad_design(spec) -> list[Design]:
    """The sweep's designs with design 2 given a negative limb length (invalid geometry)."""
    designs = sample_designs(spec)
    bad = dict(designs[2].values, limb_length_m=-0.1)
    designs[2] = Design(2, bad)
    return designs


# --------------------------------------------------------------------------------------------
# execution: serial vs Dask, failures, resuming


def test_local_dask_cluster_gives_the_serial_table_including_a_failed_design(spec, tmp_path):
    designs = with_bad_design(spec)
    serial = run_sweep(spec, tmp_path / "serial", executor="serial", designs=designs)
    dask = run_sweep(
        spec, tmp_path / "dask", executor="dask", n_workers=2, processes=False, designs=designs
    )
    assert serial.complete and dask.complete
    assert serial.evaluated == dask.evaluated == 6
    assert dask.table == serial.table
    assert dask.front == serial.front and serial.front
    for name in ("results.csv", "pareto.csv"):
        assert (tmp_path / "dask" / name).read_text() == (tmp_path / "serial" / name).read_text()
    assert [r["status"] for r in dask.table].count("failed") == 1


def test_cluster_pays_off_only_when_it_saves_more_than_its_start_up():
    start = sweep_runner.LOCAL_CLUSTER_START_S
    assert not sweep_runner.cluster_saves_time(1e6, 1)  # one worker gains nothing
    # S + R / N < R  <=>  R > S N / (N - 1): 2 S on two workers, 4/3 S on four
    assert not sweep_runner.cluster_saves_time(2 * start * 0.99, 2)
    assert sweep_runner.cluster_saves_time(2 * start * 1.01, 2)
    assert not sweep_runner.cluster_saves_time(4 / 3 * start * 0.99, 4)
    assert sweep_runner.cluster_saves_time(4 / 3 * start * 1.01, 4)


def test_auto_runs_a_small_sweep_serially_and_a_large_one_on_the_cluster(
    spec, tmp_path, monkeypatch
):
    """``executor="auto"`` stays in this process when the cluster's start-up would cost more
    than it saves, and goes to the cluster when it saves time (start-up set to zero here); both
    give the serial table, the probe's designs included."""
    designs = with_bad_design(spec)
    serial = run_sweep(spec, tmp_path / "serial", executor="serial", designs=designs)
    small = run_sweep(spec, tmp_path / "small", executor="auto", n_workers=2, designs=designs)
    assert small.executor == "serial" and small.table == serial.table
    monkeypatch.setattr(sweep_runner, "LOCAL_CLUSTER_START_S", 0.0)
    monkeypatch.setattr(sweep_runner, "AUTO_PROBE_S", 0.0)  # one design, then the cluster
    large = run_sweep(
        spec, tmp_path / "large", executor="auto", n_workers=2, processes=False, designs=designs
    )
    assert large.executor == "dask" and large.table == serial.table
    assert large.tasks >= 2  # the probe's one-design task and the cluster's
    with pytest.raises(PlannerError, match="executor"):
        run_sweep(spec, tmp_path / "bad", executor="threads", designs=designs)  # type: ignore[arg-type]


def test_failed_design_is_reported_with_its_error_and_the_rest_complete(spec, tmp_path):
    out = run_sweep(spec, tmp_path, executor="serial", designs=with_bad_design(spec))
    assert out.complete and out.failed == 1
    bad = out.table[2]
    assert bad["status"] == "failed" and not bad["feasible"]
    assert bad["error"].startswith("ScenarioError: ") and "design.limb_length_m" in bad["error"]
    assert "got -0.1" in bad["error"]
    assert all(bad[s] is None for s in spec.score_names)
    others = [r for r in out.table if r["design_id"] != 2]
    assert all(r["status"] == "ok" and r["error"] == "" for r in others)
    assert all(math.isfinite(r["volume"]) and r["volume"] > 0 for r in others)
    assert 2 not in out.front


def test_resume_skips_finished_designs_and_drops_a_cut_row(spec, tmp_path, monkeypatch):
    import planner.app.sweep_runner as runner

    reference = run_sweep(spec, tmp_path / "ref", executor="serial")
    out = tmp_path / "resumed"
    first = run_sweep(spec, out, executor="serial", designs=sample_designs(spec)[:3])
    assert not first.complete and first.evaluated == 3 and first.front == []
    with (out / "results.csv").open("a") as fh:  # an interruption in the middle of a row
        fh.write("4,ok,true,0.1")
    seen: list[int] = []

    def counting(spec_, design):
        seen.append(design.id)
        return evaluate_design(spec_, design)

    monkeypatch.setattr(runner, "evaluate_design", counting)
    second = run_sweep(spec, out, executor="serial")
    assert sorted(seen) == [3, 4, 5]
    assert second.complete and second.skipped == 3 and second.evaluated == 3
    assert second.table == reference.table and second.front == reference.front
    assert read_table(spec, out / "results.csv") == reference.table
    seen.clear()
    third = run_sweep(spec, out, executor="serial")
    assert seen == [] and third.evaluated == 0 and third.table == reference.table


def test_results_of_another_sweep_are_refused_and_restart_discards_them(tmp_path):
    spec = load_sweep(write(tmp_path))
    small = sample_designs(spec)[:1]
    run_sweep(spec, tmp_path / "out", executor="serial", designs=small)
    other = load_sweep(write(tmp_path, SWEEP.replace("seed = 3", "seed = 4"), "other.toml"))
    with pytest.raises(ScenarioError) as err:
        run_sweep(other, tmp_path / "out", executor="serial", designs=small)
    assert err.value.key == "fingerprint" and "another output folder" in str(err.value)
    again = run_sweep(other, tmp_path / "out", executor="serial", designs=small, restart=True)
    assert again.evaluated == 1


def test_parquet_table_matches_the_csv(spec, tmp_path):
    pq = pytest.importorskip("pyarrow.parquet")
    out = run_sweep(spec, tmp_path, executor="serial", designs=with_bad_design(spec))
    table = pq.read_table(out.files["parquet"]).to_pylist()
    assert table == out.table


def test_missing_dask_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)
    with pytest.raises(SweepExecutionError, match=r"screwplan\[sweep\]"):
        require_distributed()


# --------------------------------------------------------------------------------------------
# Pareto front


def brute_force_front(values: np.ndarray, senses: list[str]) -> np.ndarray:
    cost = values * np.array([1 if s == "min" else -1 for s in senses])
    n = len(cost)
    out = np.ones(n, dtype=bool)
    for i in range(n):
        for j in range(n):
            if all(cost[j] <= cost[i]) and any(cost[j] < cost[i]):
                out[i] = False
                break
    return out


@given(
    st.integers(1, 40),
    st.lists(st.sampled_from(["min", "max"]), min_size=1, max_size=4),
    st.integers(0, 2**32 - 1),
    st.booleans(),
)
def test_pareto_front_matches_brute_force(n, senses, seed, coarse):
    rng = np.random.default_rng(seed)
    values = rng.integers(0, 4, (n, len(senses))) if coarse else rng.normal(size=(n, len(senses)))
    values = values.astype(float)
    front = pareto_front(values, senses)
    np.testing.assert_array_equal(front, brute_force_front(values, senses))
    assert front.any()


def test_pareto_front_senses_and_ties():
    v = np.array([[1.0, 5.0], [2.0, 2.0], [1.0, 5.0], [3.0, 1.0], [3.0, 3.0]])
    assert pareto_front(v, ["min", "min"]).tolist() == [True, True, True, True, False]
    assert pareto_front(v, ["max", "max"]).tolist() == [True, False, True, False, True]
    assert pareto_front(v, ["min", "max"]).tolist() == [True, False, True, False, False]


# --------------------------------------------------------------------------------------------
# sampling and the design -> model builder


def test_grid_is_the_full_factorial_with_fixed_values(spec):
    designs = sample_designs(spec)
    got = [(d.values["platform_radius_m"], d.values["limb_length_m"]) for d in designs]
    assert got == [(r, L) for r in (0.08, 0.10, 0.12) for L in (0.22, 0.28)]
    assert [d.id for d in designs] == list(range(6))
    assert all(d.values["motor_travel_m"] == 0.45 for d in designs)
    assert all(d.values["revolute_axis_angle_deg"] == 0.0 for d in designs)


@pytest.mark.parametrize("method", ["latin_hypercube", "random"])
def test_random_samplers_are_seeded_and_latin_hypercube_fills_every_stratum(tmp_path, method):
    text = (
        SWEEP.replace('method = "grid"', f'method = "{method}"\nsamples = 12')
        .replace("points = 2\n", "\n")
        .replace("values = [0.08, 0.10, 0.12]", "low = 0.08\nhigh = 0.12")
    )
    spec = load_sweep(write(tmp_path, text))
    designs = sample_designs(spec)
    assert len(designs) == 12 and sample_designs(spec) == designs
    r = np.array([d.values["platform_radius_m"] for d in designs])
    L = np.array([d.values["limb_length_m"] for d in designs])
    assert np.all((r >= 0.08) & (r <= 0.12) & (L >= 0.22) & (L <= 0.28))
    if method == "latin_hypercube":
        for x, lo, hi in ((r, 0.08, 0.12), (L, 0.22, 0.28)):
            strata = np.floor((x - lo) / (hi - lo) * 12).astype(int)
            assert sorted(strata.tolist()) == list(range(12))


def test_axis_angle_zero_is_the_symmetric_design_and_angles_turn_the_axes():
    values = {"platform_radius_m": 0.1, "limb_length_m": 0.25, "revolute_axis_angle_deg": 0.0}
    model = build_model(values)
    reference = TsaiTahmasebi.symmetric(0.1, 0.25)
    pose = Pose(np.array([0.01, -0.02, 0.17]), exp_so3(np.array([0.1, 0.05, 0.2])))
    np.testing.assert_allclose(
        model.inverse_kinematics(pose), reference.inverse_kinematics(pose), atol=1e-15
    )
    e = build_model({**values, "revolute_axis_angle_deg": 25.0}).revolute_axes
    b = reference.platform_points / 0.1
    tangential = np.cross([0.0, 0.0, 1.0], b)
    np.testing.assert_allclose(np.linalg.norm(e, axis=1), 1.0)
    np.testing.assert_allclose(e[:, 2], 0.0, atol=1e-15)
    np.testing.assert_allclose(np.einsum("ij,ij->i", e, tangential), math.cos(math.radians(25)))
    np.testing.assert_allclose(np.einsum("ij,ij->i", e, b), math.sin(math.radians(25)))


# --------------------------------------------------------------------------------------------
# scores against independent computations


def per_pose_region(model, region, travel):
    """Reachability (with travel) and margins pose by pose through the reference model calls."""
    grids = np.meshgrid(*region.axes, indexing="ij")
    reach = np.zeros(grids[0].shape, dtype=bool)
    inverse = np.zeros(grids[0].shape)
    for idx in np.ndindex(reach.shape):
        p = [g[idx] for g in grids] + ([] if region.height is None else [region.height])
        pose = Pose(np.array(p), region.rotation)
        try:
            q = model.inverse_kinematics(pose)
        except UnreachablePoseError:
            continue
        if np.all(np.abs(q) <= travel):
            reach[idx] = True
            inverse[idx] = model.singularity(pose).inverse_margin
    return reach, inverse


def test_region_scores_against_per_pose_reference(spec):
    model = build_model(sample_designs(spec)[0].values)
    work = spec.scores[0].region
    for travel in (0.45, 0.2):
        reach, _ = per_pose_region(model, work, travel)
        cell = np.multiply.outer(
            np.multiply.outer(cell_widths(work.axes[0]), cell_widths(work.axes[1])),
            cell_widths(work.axes[2]),
        )
        assert 0 < reach.sum() < reach.size
        assert reachable_volume(model, work, travel) == pytest.approx(cell[reach].sum(), 1e-12)
    zone = spec.scores[2].region
    reach, inverse = per_pose_region(model, zone, 0.45)
    assert reach.all()
    assert min_margins(model, zone, 0.45)[0] == pytest.approx(inverse.min(), abs=1e-12)


def test_peak_motor_speed_against_finite_differences_of_the_inverse_kinematics(spec):
    model = build_model(sample_designs(spec)[3].values)
    task = spec.scores[4].task
    T = 1.0
    peak = peak_motor_speed(model, task, T, 0.45)
    from planner.trajectory.path import SplinePath

    path = SplinePath(model, task.poses)
    t = np.linspace(0.0, T, 4001)
    tau = t / T
    s = tau**3 * (10 - 15 * tau + 6 * tau**2)
    q = model.inverse_kinematics(path.pose(s))
    fd = np.abs(np.gradient(q, t, axis=0)).max()
    assert peak == pytest.approx(fd, rel=2e-2)
    assert peak_motor_speed(model, task, 2 * T, 0.45) == pytest.approx(peak / 2, rel=1e-12)


def test_a_task_out_of_travel_scores_inf_with_a_note_and_breaks_the_constraint(tmp_path):
    text = SWEEP.replace(
        "[[constraints]]", '[[constraints]]\nscore = "duration"\nmax = 5.0\n\n[[constraints]]', 1
    )
    spec = load_sweep(write(tmp_path, text))
    design = Design(0, dict(sample_designs(spec)[2].values, motor_travel_m=0.2))
    result = evaluate_design(spec, design)
    assert result.status == "ok" and not result.feasible
    assert result.scores["duration"] == math.inf and result.scores["peak"] == math.inf
    assert any("travel[" in n and "outside" in n for n in result.notes)
    assert any(v.startswith("duration = inf above 5") for v in result.violations)
    assert all(not math.isnan(v) for v in result.scores.values())
    ok = evaluate_design(spec, sample_designs(spec)[2])
    assert ok.feasible and 0 < ok.scores["duration"] < 5


# --------------------------------------------------------------------------------------------
# bad sweep files


BAD = [
    ('[sampling]\nmethod = "grid"', '[sampling]\nmethod = "gird"', "sampling.method"),
    ('method = "grid"', 'method = "random"', "sampling.samples"),
    ("[parameters.limb_length_m]", "[parameters.limb_lenght_m]", "parameters.limb_lenght_m"),
    ("low = 0.22\nhigh = 0.28", "low = 0.28\nhigh = 0.22", "parameters.limb_length_m.high"),
    ("low = 0.22", "low = -0.22", "parameters.limb_length_m.low"),
    ("points = 2\n", "\n", "parameters.limb_length_m.points"),
    (
        "values = [0.08, 0.10, 0.12]",
        "values = [0.08, 0.10, 0.12]\nlow = 0.1",
        "parameters.platform_radius_m.values",
    ),
    ('kind = "reachable_volume"', 'kind = "reach"', "scores[0].kind"),
    (
        'region = "work"\n\n[[scores]]\nname = "free"',
        'region = "wrok"\n\n[[scores]]\nname = "free"',
        "scores[0].region",
    ),
    (
        'scenario = "pick_and_place"\nsamples = 20\n\n[[scores]]',
        'scenario = "pick_and_plaice"\nsamples = 20\n\n[[scores]]',
        "scores[3].scenario",
    ),
    (
        'scenario = "pick_and_place"\nsamples = 20\n\n[[scores]]',
        'scenario = "pick_and_place"\nsamples = 20\nduration_s = 1.0\n\n[[scores]]',
        "scores[3].duration_s",
    ),
    ('name = "peak"', 'name = "free"', "scores[4].name"),
    ("duration_s = 1.0", "duration_s = 0", "scores[4].duration_s"),
    ('score = "zone_inverse"', 'score = "zone"', "constraints[0].score"),
    ('scores = ["free", "duration", "peak"]', 'scores = ["free", "time"]', "pareto.scores"),
    ("points = [7, 7, 5]", "points = [7, 7]", "regions.work.points"),
    ("z_m = [0.06, 0.26]", "z_m = [0.26, 0.06]", "regions.work.z_m"),
    ("[sweep]", "[sweep]\nworkers = 4", "sweep.workers"),
    ("motor_travel_m = 0.45", "motor_travel_m = 450", "design.motor_travel_m"),
    ("[design]", "[design]\nbranches = [1, 2, 1]", "design.branches"),
    ("[design]", "[design]\nlimb_length_m = 0.25", "design.limb_length_m"),
    (
        "margin = { inverse = 0.3, forward = 0.1 }",
        "margin = { inverse = 1.3 }",
        "scores[1].margin.inverse",
    ),
]


@pytest.mark.parametrize(("old", "new", "key"), BAD, ids=[b[2] for b in BAD])
def test_bad_sweep_file_names_the_key(tmp_path, old, new, key):
    assert old in SWEEP
    path = write(tmp_path, SWEEP.replace(old, new, 1))
    with pytest.raises(ScenarioError) as err:
        load_sweep(path)
    assert err.value.key == key, str(err.value)
    assert err.value.path == str(path) and key in str(err.value)


def test_unreadable_and_invalid_toml_name_the_file(tmp_path):
    with pytest.raises(ScenarioError, match="cannot read"):
        load_sweep(tmp_path / "missing.toml")
    with pytest.raises(ScenarioError, match="not valid TOML") as err:
        load_sweep(write(tmp_path, "[sweep\nname = 1"))
    assert err.value.key == ""


def test_shipped_example_sweep_loads():
    spec = load_sweep(Path(__file__).resolve().parent.parent / "sweeps" / "example.toml")
    assert {p.name for p in spec.parameters} == {
        "platform_radius_m",
        "limb_length_m",
        "revolute_axis_angle_deg",
        "motor_travel_m",
    }
    assert len(sample_designs(spec)) == spec.samples


# --------------------------------------------------------------------------------------------
# what a real cluster needs, and task-level failures


def test_spec_survives_pickling_for_remote_workers(spec):
    import pickle

    copy = pickle.loads(pickle.dumps(spec))
    design = sample_designs(spec)[1]
    assert evaluate_design(copy, design) == evaluate_design(spec, design)


def test_a_lost_task_records_its_designs_as_failed_and_the_sweep_goes_on(
    spec, tmp_path, monkeypatch
):
    import planner.app.sweep_runner as runner

    real = runner.evaluate_batch

    def flaky(spec_, designs):
        if any(d.id == 0 for d in designs):
            raise RuntimeError("worker lost")
        return real(spec_, designs)

    monkeypatch.setattr(runner, "evaluate_batch", flaky)
    out = run_sweep(spec, tmp_path, executor="dask", n_workers=2, processes=False)
    assert out.complete and out.failed == spec.batch_size
    lost = [r for r in out.table if r["status"] == "failed"]
    assert [r["design_id"] for r in lost] == [0, 1]
    assert all(r["error"] == "RuntimeError: worker lost" for r in lost)
    assert all(r["platform_radius_m"] == 0.08 for r in lost)


# --------------------------------------------------------------------------------------------
# the command


def test_cli_sweep_writes_table_front_and_plots(tmp_path, capsys):
    from planner.app.cli import main

    path = write(tmp_path)
    out = tmp_path / "out"
    assert main(["sweep", str(path), "-o", str(out), "--serial"]) == 0
    for name in ("results.csv", "pareto.csv", "pareto.png", "parameters.png", "sweep.json"):
        assert (out / name).is_file(), name
    text = capsys.readouterr().out
    assert "6 designs evaluated serially" in text and "Pareto front" in text
    assert main(["sweep", str(path), "-o", str(out), "--serial", "--no-plots"]) == 0
    assert "0 designs evaluated serially" in capsys.readouterr().out


def test_cli_interrupted_sweep_says_its_rows_are_kept(tmp_path, capsys, monkeypatch):
    """An interrupted sweep keeps the rows it wrote (rerun to resume): its messages say so, not
    that the previous outputs are unchanged (the other commands' atomic output sets)."""
    from planner.app.cli import main

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(sweep_runner, "run_sweep", interrupted)
    out = tmp_path / "out"
    assert main(["sweep", str(write(tmp_path)), "-o", str(out), "--no-plots"]) == 130
    err = capsys.readouterr().err
    assert f"the results so far are in {out}; rerun the same command to resume" in err, err
    assert err.splitlines()[-1] == "screwplan: interrupted"
    assert "previous outputs are unchanged" not in err


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--workers", "0"], "--workers"),
        (["--serial", "--scheduler", "tcp://127.0.0.1:1"], "--serial"),
        (["--batch-size", "0"], "--batch-size"),
    ],
)
def test_cli_bad_arguments_exit_2(tmp_path, capsys, args, needle):
    from planner.app.cli import main

    assert main(["sweep", str(write(tmp_path)), "-o", str(tmp_path / "o"), *args]) == 2
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err


def test_cli_bad_sweep_file_exits_2_naming_file_and_key(tmp_path, capsys):
    from planner.app.cli import main

    path = write(tmp_path, SWEEP.replace('kind = "reachable_volume"', 'kind = "volume"'))
    assert main(["sweep", str(path), "-o", str(tmp_path / "o"), "--serial"]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and "scores[0].kind" in err and "Traceback" not in err


def test_existing_scheduler_by_address_and_an_unreachable_one(spec, tmp_path, monkeypatch):
    import logging

    import planner.app.sweep_runner as runner

    distributed = require_distributed()
    with distributed.LocalCluster(
        n_workers=1, processes=False, dashboard_address=None, silence_logs=logging.ERROR
    ) as cluster:
        out = run_sweep(spec, tmp_path / "a", scheduler=cluster.scheduler_address, batch_size=4)
    serial = run_sweep(spec, tmp_path / "b", executor="serial")
    assert out.complete and out.table == serial.table
    monkeypatch.setattr(runner, "CONNECT_TIMEOUT", "0.5s")
    with pytest.raises(SweepExecutionError, match="cannot reach the Dask scheduler"):
        run_sweep(spec, tmp_path / "c", scheduler="tcp://127.0.0.1:1")


def test_a_client_of_this_process_on_that_scheduler_is_used_and_left_open(
    spec, tmp_path, monkeypatch
):
    """With a client already connected to the scheduler, the sweep runs on it (no second
    connection) and leaves it open for the caller; rows as serially."""
    import logging

    distributed = require_distributed()
    serial = run_sweep(spec, tmp_path / "serial", executor="serial")
    with (
        distributed.LocalCluster(
            n_workers=1, processes=False, dashboard_address=None, silence_logs=logging.ERROR
        ) as cluster,
        distributed.Client(cluster) as client,
    ):

        def no_new_client(*args, **kwargs):
            raise AssertionError("a second client was opened")

        monkeypatch.setattr(distributed, "Client", no_new_client)
        out = run_sweep(spec, tmp_path / "a", scheduler=cluster.scheduler_address, batch_size=2)
        again = run_sweep(spec, tmp_path / "b", scheduler=cluster.scheduler_address)
        assert client.status == "running"
        assert client.submit(sum, [1, 2]).result() == 3
    assert out.table == serial.table == again.table


def test_the_module_docstring_example_is_a_valid_sweep(tmp_path):
    import planner.app.sweep_spec

    doc = planner.app.sweep_spec.__doc__
    text = doc[doc.index("    [sweep]") : doc.index("Design parameters\n")]
    spec = load_sweep(write(tmp_path, "\n".join(line[4:] for line in text.splitlines())))
    result = evaluate_design(spec, sample_designs(spec)[0])
    assert result.status == "ok" and set(result.scores) == {"free_volume_m3", "pick_time_s"}


# --------------------------------------------------------------------------------------------
# one implementation shared with the scenario loader and the command line


def test_region_score_is_what_the_public_scores_and_evaluate_design_give(spec):
    from planner.app.sweep import free_volume, region_map, region_score
    from planner.errors import PlannerError

    design = sample_designs(spec)[0]
    model = build_model(design.values)
    travel = design.values["motor_travel_m"]
    work, margin = spec.scores[1].region, spec.scores[1].margin
    wmap = region_map(model, work, travel)
    result = evaluate_design(spec, design)
    assert region_score("reachable_volume", wmap) == reachable_volume(model, work, travel)
    assert region_score("reachable_volume", wmap) == result.scores["volume"]
    assert region_score("free_volume", wmap, margin) == free_volume(model, work, margin, travel)
    assert region_score("free_volume", wmap, margin) == result.scores["free"]
    assert 0 < result.scores["free"] < result.scores["volume"]
    zone = spec.scores[2].region
    zmap = region_map(model, zone, travel)
    assert (
        region_score("min_inverse_margin", zmap),
        region_score("min_forward_margin", zmap),
    ) == min_margins(model, zone, travel)
    assert region_score("min_inverse_margin", zmap) == result.scores["zone_inverse"]
    with pytest.raises(PlannerError, match="not a region score"):
        region_score("duration", wmap)
    with pytest.raises(PlannerError, match="needs a SingularityMargin"):
        region_score("free_volume", wmap)


@pytest.mark.parametrize(
    ("branches", "words"),
    [("[1, 2, 1]", r"each \+1 or -1, got \[1, 2, 1\]"), ("[true, 1, 1]", "not booleans")],
)
def test_branches_are_checked_as_in_a_scenario_file(tmp_path, branches, words):
    path = write(tmp_path, SWEEP.replace("[design]", f"[design]\nbranches = {branches}", 1))
    with pytest.raises(ScenarioError, match=words) as err:
        load_sweep(path)
    assert err.value.key == "design.branches"


def test_a_duration_score_on_a_scenario_with_a_jerk_limit_is_rejected(tmp_path):
    from planner.app.scenario import scenarios_dir

    text = (scenarios_dir() / "pick_and_place.toml").read_text(encoding="utf-8")
    (tmp_path / "jerky.toml").write_text(
        text.replace("[limits]\n", "[limits]\njerk_m_per_s3 = 50\n"), encoding="utf-8"
    )
    sweep = SWEEP.replace(
        'kind = "duration"\nscenario = "pick_and_place"',
        'kind = "duration"\nscenario = "jerky.toml"',
    )
    assert sweep != SWEEP
    with pytest.raises(ScenarioError, match="second order") as err:
        load_sweep(write(tmp_path, sweep))
    assert err.value.key == "scores[3].scenario"
    # the peak motor speed does not time the path: a jerk limit there is fine
    peak = SWEEP.replace(
        'name = "peak"\nkind = "peak_motor_speed"\nscenario = "pick_and_place"',
        'name = "peak"\nkind = "peak_motor_speed"\nscenario = "jerky.toml"',
    )
    assert peak != SWEEP
    assert load_sweep(write(tmp_path, peak, "peak.toml")).scores[4].task.limits.jerk is not None


def test_sweep_argument_errors_raise_the_cli_bad_input_error(tmp_path):
    import argparse

    from planner.app._cli_common import BadInputError
    from planner.app.sweep_cli import add_sweep_parser

    parser = argparse.ArgumentParser()
    add_sweep_parser(parser.add_subparsers())
    path = str(write(tmp_path))
    for extra, flag in (
        (["--workers", "0"], "--workers"),
        (["--batch-size", "0"], "--batch-size"),
        (["--serial", "--workers", "2"], "--serial"),
    ):
        args = parser.parse_args(["sweep", path, "-o", str(tmp_path / "o"), *extra])
        with pytest.raises(BadInputError, match=flag):
            args.func(args)
    blocker = tmp_path / "file"
    blocker.write_text("x")
    args = parser.parse_args(["sweep", path, "-o", str(blocker), "--serial"])
    with pytest.raises(BadInputError, match="-o"):
        args.func(args)
