"""Design sweeps that answer and scale: the shipped examples, certificate shortfalls, resuming
after SIGKILL, serial / local / separately started clusters, batch sizing and the report."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from test_sweep import SWEEP, write

from planner.app.sweep import (
    Design,
    build_model,
    evaluate_design,
    failure_reason,
    load_sweep,
    motor_range,
    region_map,
    sample_designs,
)
from planner.app.sweep_results import (
    PARQUET_METADATA_KEY,
    failure_groups,
    front_ids,
    read_table,
    write_report,
)
from planner.app.sweep_runner import LOCAL_CLUSTER_CONFIG, BatchSizer, local_cluster, run_sweep
from planner.errors import PlannerError, ScenarioError
from screwkin import Pose

ROOT = Path(__file__).resolve().parent.parent
EXAMPLE = ROOT / "sweeps" / "example.toml"
GOUGH_STEWART = ROOT / "sweeps" / "gough_stewart.toml"


@pytest.fixture(scope="module")
def example():
    return load_sweep(EXAMPLE)


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """The 12-design grid sweep of test_sweep with a third limb length."""
    text = SWEEP.replace("points = 2\n", "points = 4\n", 1)
    return load_sweep(write(tmp_path_factory.mktemp("small"), text))


# --------------------------------------------------------------------------------------------
# the shipped examples answer


def test_shipped_example_on_a_handful_of_designs_scores_all_and_has_a_front(example, tmp_path):
    spec = replace(example, samples=6)
    out = run_sweep(spec, tmp_path, executor="serial")
    assert out.complete and out.failed == 0
    assert all(r["status"] == "ok" for r in out.table)
    assert out.front, "no Pareto front on the example"
    for r in out.table:
        if r["design_id"] in out.front:
            assert r["feasible"] and all(np.isfinite(r[n]) for n in spec.pareto)
    # the front is what a brute-force dominance check of the feasible, finite rows gives
    cand = [r for r in out.table if r["feasible"] and all(np.isfinite(r[n]) for n in spec.pareto)]
    sign = np.array([1.0 if s == "min" else -1.0 for s in spec.senses()])
    brute = []
    for a in cand:
        va = np.array([a[n] for n in spec.pareto]) * sign
        dominated = any(
            np.all(vb <= va) and np.any(vb < va)
            for b in cand
            if (vb := np.array([b[n] for n in spec.pareto]) * sign) is not None
        )
        if not dominated:
            brute.append(a["design_id"])
    assert sorted(out.front) == sorted(brute)
    for r in out.table:  # every timed duration carries its certified bound
        for s in spec.scores:
            if s.kind == "duration" and np.isfinite(r[s.name]):
                assert r[f"{s.name}_bound"] is not None and r[f"{s.name}_bound"] >= 0


def test_parquet_has_typed_columns_and_the_spec_in_its_metadata(example, tmp_path):
    pa = pytest.importorskip("pyarrow")
    pq = pytest.importorskip("pyarrow.parquet")
    spec = replace(example, samples=3)
    out = run_sweep(spec, tmp_path, executor="serial")
    table = pq.read_table(tmp_path / "results.parquet")
    types = dict(zip(table.schema.names, table.schema.types, strict=True))
    assert types["design_id"] == pa.int64() and types["feasible"] == pa.bool_()
    for c in spec.numeric_columns:
        assert types[c] == pa.float64(), c
    assert types["status"] == pa.string() and types["notes"] == pa.string()
    meta = json.loads(table.schema.metadata[PARQUET_METADATA_KEY])
    assert meta["fingerprint"] == spec.fingerprint and meta["columns"] == list(spec.columns)
    assert [p["name"] for p in meta["parameters"]] == list(spec.swept_names)
    assert table.to_pylist() == out.table


def test_a_timing_the_chord_certificate_cannot_reach_is_scored_certified_and_feasible(example):
    """Design 0 of the example: the 1 % chord certificate on the tour needs more than
    MAX_GRIDPOINTS check intervals (its bound stays above 100 %, and the timing it left exceeded
    the acceleration limit by 10 % at 4 kHz). The duration is scored with the local bound, which
    is within 1 % (recomputed independently), and a dense check of the timing holds every rate
    limit to within that bound."""
    from planner.app.sweep import design_limits, scenario_timing
    from planner.topp.certificate import discretisation_bound
    from planner.topp.local_bound import local_bound
    from planner.topp.rows import stage_constraints, topp_limits
    from planner.trajectory.verification import check_trajectory

    design = sample_designs(example)[0]
    result = evaluate_design(example, design)
    assert result.status == "ok"
    bound = result.bounds["tour_time_s"]
    assert np.isfinite(result.scores["tour_time_s"]) and 0 < bound <= 0.01
    assert result.row(example)["tour_time_s_bound"] == bound

    task = next(s.task for s in example.scores if s.name == "tour_time_s")
    model = build_model(design.values, example.model, example.robot)
    traj = scenario_timing(model, task, motor_range(design.values))
    assert traj.duration == result.scores["tour_time_s"]
    cert = traj.certificate
    assert cert.met and traj.warning == "" and cert.bound.method == "local"
    lim = design_limits(task.limits, motor_range(design.values))
    assert discretisation_bound(traj.path, lim, traj.timing).excess > 1.0
    terms = stage_constraints(traj.path, topp_limits(model, lim), traj.timing.s[[0, -1]], 0).terms
    assert local_bound(traj.path, traj.timing, terms).excess == pytest.approx(bound, rel=1e-9)
    check = check_trajectory(traj, lim, rate=4000.0)
    rates = ("velocity", "acceleration", "foot_speed", "foot_acceleration")
    worst = max(v for k, v in check.families.items() if k.startswith(rates))
    assert worst <= bound + 1e-9


def test_gough_stewart_example_sweeps_a_registered_model(tmp_path):
    spec = load_sweep(GOUGH_STEWART)
    assert spec.model == "gough_stewart" and "motor_upper_m" in spec.swept_names
    assert spec.fixed["motor_lower_m"] == 0.20
    out = run_sweep(replace(spec, samples=4), tmp_path, executor="serial")
    assert out.complete and out.failed == 0
    design = sample_designs(replace(spec, samples=4))[1]
    model = build_model(design.values, spec.model, spec.robot)
    assert type(model).__name__ == "GoughStewart"
    assert model.platform_points.shape == (6, 3)
    # the pose-by-pose workspace map against the leg lengths computed here
    region = next(s.region for s in spec.scores if s.name == "reachable_volume_m3")
    lo, hi = motor_range(design.values)
    wmap = region_map(model, region, (lo, hi))
    grid = np.stack(np.meshgrid(*region.axes, indexing="ij"), axis=-1).reshape(-1, 3)
    legs = np.array([np.asarray(model.inverse_kinematics(Pose(p, np.eye(3)))) for p in grid])
    inside = np.all((legs >= lo) & (legs <= hi), axis=1)
    assert np.array_equal(wmap.reachable.reshape(-1), inside)
    assert 0 < inside.sum() < len(inside)


def test_a_sweep_of_an_unregistered_key_or_a_bad_range_names_it(tmp_path):
    text = GOUGH_STEWART.read_text()
    bad = write(tmp_path, text.replace("[parameters.base_radius_m]", "[parameters.base_radios_m]"))
    with pytest.raises(ScenarioError) as err:
        load_sweep(bad)
    # the robot's reader misses base_radius_m and points at the misspelt parameter
    assert err.value.key == "design.base_radius_m" and "base_radios_m" in str(err.value)
    bad = write(tmp_path, text.replace("high = 30.0", "high = 75.0", 1), "b.toml")
    with pytest.raises(ScenarioError) as err:
        load_sweep(bad)
    assert err.value.key == "parameters.base_half_angle_deg.high"
    bad = write(tmp_path, text.replace("low = 0.38", "low = 0.15"), "c.toml")
    with pytest.raises(ScenarioError) as err:
        load_sweep(bad)
    assert err.value.key == "parameters.motor_upper_m.low"
    tt = write(tmp_path, text.replace('model = "gough_stewart"', 'model = "tsai_tahmasebi"'), "d")
    with pytest.raises(ScenarioError) as err:
        load_sweep(tt)
    assert err.value.key.startswith("parameters.base_radius_m")


# --------------------------------------------------------------------------------------------
# failures, counts and the report


def test_failures_are_grouped_by_reason_and_progress_agrees_with_the_summary(small, tmp_path):
    designs = sample_designs(small)
    for k in (2, 5, 7):
        designs[k] = Design(k, dict(designs[k].values, limb_length_m=-0.1 - 0.01 * k))
    calls: list[tuple[int, int, int]] = []
    first = run_sweep(
        small, tmp_path, executor="serial", designs=designs[:6], progress=lambda *a: calls.append(a)
    )
    assert calls[-1] == (6, 6, 2) and first.failed == 2
    calls.clear()
    second = run_sweep(
        small, tmp_path, executor="serial", designs=designs, progress=lambda *a: calls.append(a)
    )
    assert calls[0] == (6, 12, 2), "the resumed progress starts from the rows already there"
    assert calls[-1] == (12, 12, 3) and second.failed == 3 and second.skipped == 6
    groups = failure_groups(second.table)
    assert len(groups) == 1 and groups[0][1] == 3
    assert "design.limb_length_m" in groups[0][0] and "#" in groups[0][0]
    assert failure_reason("E: s = 0.25, 1e-3 and 7") == "E: s = #, # and #"


def test_report_reads_a_running_results_file_without_touching_it(small, tmp_path):
    run_sweep(small, tmp_path, executor="serial", designs=sample_designs(small)[:7])
    results = tmp_path / "results.csv"
    with results.open("a") as fh:  # a row being written right now
        fh.write("9,ok,true,0.1,0.2")
    before = results.read_bytes()
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no matplotlib warning (legend, layout) either
        summary, table, front, files = write_report(tmp_path)
    assert results.read_bytes() == before
    assert [r["design_id"] for r in table] == list(range(7))
    assert front == front_ids(summary, table) and front
    with (tmp_path / "pareto.csv").open() as fh:
        ids = [int(r["design_id"]) for r in csv.DictReader(fh)]
    assert sorted(ids) == sorted(front)
    assert (tmp_path / "pareto.png").stat().st_size > 0 and "parameters_plot" in files
    with pytest.raises(ScenarioError, match="no sweep results here"):
        write_report(tmp_path / "nothing")


def test_cli_report_prints_the_front_and_exits_0(small, tmp_path, capsys):
    from planner.app.cli import main

    run_sweep(small, tmp_path, executor="serial", designs=sample_designs(small)[:5])
    assert main(["sweep", "--report", str(tmp_path), "--no-plots"]) == 0
    text = capsys.readouterr().out
    assert "5 designs with a row" in text and "Pareto front" in text
    assert main(["sweep", str(small.path), "--report", str(tmp_path)]) == 2


def test_batch_sizer_follows_the_measured_cost():
    sizer = BatchSizer("auto", threads=2)
    assert sizer.next_size(1000) == 1  # nothing measured yet: one design per task
    sizer.record(1, 0.1)
    sizer.record(2, 0.2)
    sizer.record(1, 8.0)  # a cold worker compiling: the median ignores it
    assert sizer.cost == pytest.approx(0.1)
    assert sizer.next_size(1000) == 20  # TARGET_TASK_S / cost
    assert sizer.next_size(40) == 10  # two tasks per thread of what is left
    assert sizer.next_size(4) == 1  # but at least MIN_TASK_S (0.1 s) of CPU per task
    sizes, left = [], 100
    while left:
        sizes.append(min(left, sizer.next_size(left)))
        left -= sizes[-1]
    # guided self-scheduling: the tasks shrink as the work runs out, so the workers finish
    # together (at most one short task apart)
    assert sizes[:3] == [20, 20, 15] and sizes == sorted(sizes, reverse=True)
    assert sizes[-1] == 1 and sum(sizes) == 100
    sizer.record(1, 1.0)
    sizer.record(1, 1.0)
    assert sizer.next_size(3) == 1
    assert BatchSizer(7, threads=2).next_size(3) == 7
    for bad in (0, -1, "big", True, 2.5):
        with pytest.raises(PlannerError, match="batch_size"):
            BatchSizer(bad, 1)


# --------------------------------------------------------------------------------------------
# resuming after SIGKILL, and one result wherever it runs


SCHEDULER = (sys.executable, "-m", "distributed.cli.dask_scheduler", "--no-dashboard")
WORKER = (sys.executable, "-m", "distributed.cli.dask_worker", "--no-dashboard")
WORKER += ("--nthreads", "1", "--nworkers", "1")


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _data_lines(path: Path) -> int:
    return max(0, path.read_bytes().count(b"\n") - 1) if path.exists() else 0


def test_resume_after_sigkill_mid_batch_gives_the_uninterrupted_table(small, tmp_path):
    reference = run_sweep(small, tmp_path / "ref", executor="serial")
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "planner.app.cli", "sweep", str(small.path), "-o", str(out)]
    cmd += ["--serial", "--batch-size", "3", "--no-plots"]
    proc = subprocess.Popen(
        cmd, cwd=ROOT, env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    try:
        deadline = time.monotonic() + 300
        while _data_lines(out / "results.csv") < 3 and proc.poll() is None:
            assert time.monotonic() < deadline, "the sweep wrote no batch"
            time.sleep(0.005)
        os.kill(proc.pid, signal.SIGKILL)  # in the middle of the second batch
    finally:
        proc.wait()
    assert proc.returncode == -signal.SIGKILL, "the sweep finished before it could be killed"
    rows_at_kill = _data_lines(out / "results.csv")
    assert 3 <= rows_at_kill < 12
    with (out / "results.csv").open("a") as fh:  # and a row torn by the kill
        fh.write("11,ok,true,0.08,0.2")
    resumed = run_sweep(small, out, executor="serial")
    assert resumed.complete and resumed.skipped == rows_at_kill
    assert resumed.table == reference.table and resumed.front == reference.front
    ids = [int(r["design_id"]) for r in csv.DictReader((out / "results.csv").open())]
    assert ids == list(range(12)), "duplicated, missing or torn rows"
    assert (out / "results.csv").read_bytes() == (tmp_path / "ref" / "results.csv").read_bytes()
    assert read_table(small, out / "results.csv") == reference.table


def test_serial_local_cluster_and_a_separately_started_scheduler_give_identical_rows(
    small, tmp_path
):
    pytest.importorskip("distributed")
    designs = sample_designs(small)
    designs[4] = Design(4, dict(designs[4].values, limb_length_m=-0.2))  # and one failure
    serial = run_sweep(small, tmp_path / "serial", executor="serial", designs=designs)
    local = run_sweep(small, tmp_path / "local", executor="dask", n_workers=2, designs=designs)
    file = tmp_path / "scheduler.json"
    common = dict(cwd=ROOT, env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    scheduler = subprocess.Popen(
        [*SCHEDULER, "--host", "127.0.0.1", "--port", "0", "--scheduler-file", str(file)],
        **common,
    )
    worker = None
    try:
        deadline = time.monotonic() + 120
        while not file.exists():
            assert time.monotonic() < deadline and scheduler.poll() is None, "no scheduler"
            time.sleep(0.05)
        time.sleep(0.2)
        address = json.loads(file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        worker = subprocess.Popen(
            [*WORKER, "--scheduler-file", str(file), "--host", "127.0.0.1"],
            **common,
        )
        import distributed

        with distributed.Client(address, timeout="60s") as client:
            client.wait_for_workers(1, timeout=120)
        remote = run_sweep(small, tmp_path / "remote", scheduler=address, designs=designs)
    finally:
        for p in (worker, scheduler):
            if p is not None:
                p.terminate()
                try:
                    p.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
    assert serial.complete and local.complete and remote.complete
    assert serial.table == local.table == remote.table
    assert sum(r["status"] == "failed" for r in remote.table) == 1
    text = (tmp_path / "serial" / "results.csv").read_bytes()
    assert (tmp_path / "local" / "results.csv").read_bytes() == text
    assert (tmp_path / "remote" / "results.csv").read_bytes() == text


def _faults_and_environment(spec, design):
    """On a worker: minor page faults of one (warm) evaluation of ``design``, and the
    allocator / thread-count variables of the worker's environment."""
    import resource

    from planner.app.sweep import evaluate_design

    evaluate_design(spec, design)  # the compiled kernels loaded, the allocator warm
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    result = evaluate_design(spec, design)
    faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before
    names = ("MALLOC_TRIM_THRESHOLD_", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS")
    return result.status, faults, {k: os.environ.get(k) for k in names}


def test_a_local_cluster_worker_evaluates_a_design_without_page_fault_churn(example):
    """Dask's nanny exports MALLOC_TRIM_THRESHOLD_=65536 to its workers by default, which froze
    glibc's heap so that each workspace-grid array was faulted in afresh: about 1 400 minor page
    faults per example design (20-30 % more CPU than serially). The runner's cluster keeps
    glibc's own thresholds (a handful of faults) and one BLAS / OpenMP thread per worker."""
    distributed = pytest.importorskip("distributed")
    design = sample_designs(example)[0]
    with local_cluster(n_workers=1) as cluster, distributed.Client(cluster) as client:
        status, faults, env = client.submit(_faults_and_environment, example, design).result()
    assert status == "ok"
    assert faults < 200, f"{faults} minor page faults for one design on a worker ({env})"
    assert env == {
        "MALLOC_TRIM_THRESHOLD_": None,
        "OMP_NUM_THREADS": "1",
        "OPENBLAS_NUM_THREADS": "1",
    }


def _flatten(tree, prefix=""):
    for key, value in tree.items():
        if isinstance(value, dict):
            yield from _flatten(value, f"{prefix}{key}.")
        else:
            yield f"{prefix}{key}", value


def test_the_readme_dask_configuration_for_hand_started_workers_is_the_local_clusters():
    yaml = pytest.importorskip("yaml")
    text = (ROOT / "README.md").read_text()
    start = text.index("```yaml\ndistributed:")
    block = text[start + len("```yaml\n") : text.index("```", start + 3)]
    assert dict(_flatten(yaml.safe_load(block))) == LOCAL_CLUSTER_CONFIG
