"""Running a design sweep: serially or on a Dask cluster, with a results file that resumes.

Execution
---------
The designs of a sweep (:func:`planner.app.sweep.sample_designs`) are cut into batches; one
batch is one task (:func:`evaluate_batch`), so the scheduling overhead of a task (about a
millisecond on ``dask.distributed``) is shared by the whole batch. The serial executor runs the
batches in this process; the ``"dask"`` executor submits them to a ``dask.distributed`` cluster:
by default a :class:`distributed.LocalCluster` with one single-threaded worker process per core
of this machine, or an existing cluster given by its scheduler address (``tcp://host:8786``; its
workers need ``screwplan`` installed), through this process's default client when that is
connected to it already (a notebook's), else a client of the run's own. At most
:data:`IN_FLIGHT_PER_THREAD` batches per worker thread are in flight at once, so a sweep of any
size keeps memory bounded.

Batch size: a fixed number of designs per task (``batch_size``), or ``"auto"`` (the default):
the first round of tasks holds one design each; every task reports its CPU time (its thread's:
the sizes do not depend on how busy the machine is), and later batches hold
``TARGET_TASK_S / c`` designs (``c`` the median per-design CPU time so far), at most the
remaining designs over :data:`MIN_TASKS_PER_THREAD` times the worker threads, but at least
``MIN_TASK_S / c`` (so a task's scheduling overhead stays small against its compute) and at
least one. The tasks thus shrink as the work runs out (guided self-scheduling, Polychronopoulos
and Kuck 1987): the workers run large tasks while much is left and finish on short ones, so
the last worker to finish waits for at most one short task, not for a full-size one.

A design that fails (an invalid geometry, a numerical error) is recorded with its error and the
sweep goes on; a task lost with its worker records every design of its batch as failed.

Results and resuming
--------------------
Rows are appended to ``DIR/results.csv`` (:mod:`planner.app.sweep_results`) as batches arrive.
``DIR/sweep.json`` records the sweep (name, fingerprint of the sweep file and its scenarios, and
its description). Running the same sweep into the same ``DIR`` again skips every design already
in the results (failed ones included: rerun with ``restart=True``, or delete their rows, to retry
them) and evaluates the rest, so an interrupted sweep resumes where it stopped; a row cut short
by the interruption is dropped and evaluated again. A different sweep file is refused. The
progress callback counts the rows already there (and their failures) from the start.

The ``"auto"`` executor (what ``screwplan sweep`` runs without ``--serial``, ``--workers`` or
``--scheduler``) starts in this process: it evaluates designs one by one for
:data:`AUTO_PROBE_S`, estimates the rest's serial time ``R`` from their median wall time, and
goes on serially unless a local cluster of ``N`` workers would finish sooner, i.e. unless
``S + R / N < R`` with ``S`` = :data:`LOCAL_CLUSTER_START_S` (the cluster's start-up: process
start, imports and the compiled kernels on every worker). The shipped example (96 designs, about
2 s serially) thus runs serially, a sweep of minutes on the cluster; the probe's designs are
recorded like any others, so the table does not depend on the choice.

Dask is an optional dependency (``pip install 'screwplan[sweep]'``), imported only when the
``"dask"`` executor is used.
"""

from __future__ import annotations

import json
import logging
import math
import os
import statistics
import time
import uuid
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from ..errors import PlannerError, ScenarioError
from .sweep import Design, SweepSpec, evaluate_design, sample_designs
from .sweep_results import (
    MANIFEST,
    PARETO_CSV,
    RESULTS_CSV,
    RESULTS_PARQUET,
    ResultsFile,
    finalize,
    read_table,
)
from .sweep_spec import AUTO

__all__ = [
    "AUTO_PROBE_S",
    "IN_FLIGHT_PER_THREAD",
    "LOCAL_CLUSTER_CONFIG",
    "LOCAL_CLUSTER_START_S",
    "MIN_TASKS_PER_THREAD",
    "MIN_TASK_S",
    "RESULTS_CSV",
    "TARGET_TASK_S",
    "BatchSizer",
    "Executor",
    "ProgressCallback",
    "SweepExecutionError",
    "SweepOutcome",
    "cluster_saves_time",
    "evaluate_batch",
    "finalize",
    "local_cluster",
    "read_table",
    "require_distributed",
    "run_sweep",
]

#: Batches in flight per worker thread on a cluster.
IN_FLIGHT_PER_THREAD = 3

#: Compute time an automatically sized task aims at, s.
TARGET_TASK_S = 2.0

#: Automatically sized batches hold at most the remaining designs over this many tasks per
#: thread (guided self-scheduling's divisor): 2 makes 12 tasks of the example's 96 designs on 2
#: workers, 4 made 17 for the same tail (18 alternating runs: 1.73-1.86x against 1.55-1.78x).
MIN_TASKS_PER_THREAD = 2

#: ... but hold at least this much CPU time, s: a task costs the scheduler, this process and its
#: worker about 12 ms of CPU on a loaded two-core machine (7 ms here, 5 ms on the worker;
#: measured with 60 tasks of 20 ms, dask 2024, load 7.5). Only the last few tasks of a sweep are
#: this short (the guided sizes), so their overhead stays a few per cent of the sweep's CPU,
#: while the idle tail (the other workers waiting for the last task) is at most one such task.
MIN_TASK_S = 0.1

#: Dask settings of the local cluster :func:`run_sweep` starts: no statistical profiler, no GIL
#: monitor, slower system and memory monitors and event-loop ticks. An idle 2-worker cluster then
#: takes about 2.5 % of a core instead of 16-18 % (its monitors poll every 1-100 ms by default),
#: which is CPU the designs get on a busy machine. And the worker processes keep glibc's own
#: malloc thresholds: Dask's nanny exports ``MALLOC_TRIM_THRESHOLD_=65536`` to its workers by
#: default, so glibc hands the top of the heap back to the system whenever 64 kB of it are free,
#: and a design's next workspace-grid arrays (13 125 poses) fault those pages in again: about
#: 1 400 minor page faults and 20-30 % more CPU per example design than the same design in a
#: plain process (measured serially with the variable set: 0.029 vs 0.023 s, 1 400 vs 2 faults
#: per design; with a 128 MB threshold, 4-12 faults). The BLAS / OpenMP thread counts of the
#: nanny's default (one thread each) stay. A cluster started by hand takes the same settings
#: from a Dask configuration file (README, "Design sweeps").
LOCAL_CLUSTER_CONFIG: dict[str, Any] = {
    "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
    "distributed.worker.profile.enabled": False,
    "distributed.admin.system-monitor.gil.enabled": False,
    "distributed.admin.system-monitor.interval": "2s",
    "distributed.admin.tick.interval": "500ms",
    "distributed.worker.memory.monitor-interval": "1s",
    "distributed.scheduler.work-stealing-interval": "1s",
}

#: ``executor="auto"``: how long designs are evaluated in this process to measure their cost, s.
AUTO_PROBE_S = 1.0

#: Start-up of a local cluster, s: process start, imports and loading the compiled kernels on
#: every worker, until the first task runs. Measured with ``benchmarks/bench_sweep.py``'s cold
#: start on a two-core machine: about 2.5 s idle (3.9 s for the 96-design example, 1.4 s of it
#: the designs), about 10 s at load 3.6. ``executor="auto"`` starts a cluster only when it
#: saves more than this; the value errs toward staying in this process, whose cost is known.
LOCAL_CLUSTER_START_S = 6.0

#: How long to try to reach an existing scheduler (a Dask time string).
CONNECT_TIMEOUT = "10s"

#: ``progress(done, total, failed)``: designs with a row so far (skipped ones included), designs
#: in the sweep, failed designs with a row so far (skipped ones included).
ProgressCallback = Callable[[int, int, int], None]

Executor = Literal["serial", "dask", "auto"]


class SweepExecutionError(PlannerError):
    """The sweep could not be run: Dask missing, or the scheduler unreachable."""


def require_distributed() -> Any:
    """Import and return ``dask.distributed``.

    Raises
    ------
    SweepExecutionError
        When Dask is not installed, naming the extra that brings it.
    """
    try:
        import distributed
    except ImportError as exc:
        raise SweepExecutionError(
            "running a sweep on Dask needs dask.distributed: pip install 'screwplan[sweep]' "
            "(or pip install 'dask[distributed]'), or run it serially (--serial, "
            f"executor='serial') ({exc})"
        ) from None
    return distributed


# --------------------------------------------------------------------------------------------
# one task


def evaluate_batch(spec: SweepSpec, designs: Sequence[Design]) -> list[dict[str, Any]]:
    """Evaluate designs one after another; one results row each (never raises for a design)."""
    return [evaluate_design(spec, d).row(spec) for d in designs]


def _timed_batch(
    spec: SweepSpec, designs: Sequence[Design]
) -> tuple[list[dict[str, Any]], float, float]:
    """:func:`evaluate_batch`, its compute time (s, wall time on the worker) and its CPU time
    (s, the worker thread's)."""
    start, cpu = time.perf_counter(), time.thread_time()
    rows = evaluate_batch(spec, designs)
    return rows, time.perf_counter() - start, time.thread_time() - cpu


def _failed_rows(spec: SweepSpec, designs: Sequence[Design], error: str) -> list[dict[str, Any]]:
    rows = []
    for d in designs:
        row: dict[str, Any] = dict.fromkeys(spec.columns)
        row.update(design_id=d.id, status="failed", feasible=False)
        row.update({k: float(v) for k, v in d.values.items()})
        row.update(violations="", notes="", error=error)
        rows.append(row)
    return rows


class BatchSizer:
    """Designs per task: fixed, or from the measured per-design cost (module docstring).

    Parameters
    ----------
    size
        A positive number of designs, or ``"auto"``.
    threads
        Worker threads that run tasks at once.
    """

    def __init__(self, size: int | str, threads: int) -> None:
        if size != AUTO and not (isinstance(size, int) and not isinstance(size, bool) and size > 0):
            raise PlannerError(f"batch_size must be a positive integer or 'auto', got {size!r}")
        self.fixed = None if size == AUTO else int(size)
        self.threads = max(1, int(threads))
        self.costs: list[float] = []

    def record(self, designs: int, seconds: float) -> None:
        """Note that a task of ``designs`` designs took ``seconds`` of CPU time."""
        if designs > 0 and seconds >= 0:
            self.costs.append(seconds / designs)

    @property
    def cost(self) -> float | None:
        """Median measured CPU time per design, s (``None`` before any task reported)."""
        return statistics.median(self.costs) if self.costs else None

    def next_size(self, remaining: int) -> int:
        """Designs for the next task, with ``remaining`` designs not yet submitted."""
        if self.fixed is not None:
            return self.fixed
        cost = self.cost
        if cost is None:
            return 1
        by_cost = max(1, round(TARGET_TASK_S / max(cost, 1e-9)))
        guided = math.ceil(remaining / (MIN_TASKS_PER_THREAD * self.threads))
        floor = math.ceil(MIN_TASK_S / max(cost, 1e-9))
        return max(1, min(by_cost, max(guided, floor)))


# --------------------------------------------------------------------------------------------
# running


@dataclass(frozen=True)
class SweepOutcome:
    """What a run of a sweep did.

    Attributes
    ----------
    table
        Every row in the results so far, sorted by design id.
    front
        Design ids on the Pareto front (empty until the sweep is complete).
    evaluated
        Designs evaluated by this run.
    skipped
        Designs skipped because the results already had them.
    failed
        Failed designs in the whole table.
    complete
        True when every design of the sweep has a row.
    elapsed
        Wall time of the evaluation, s (cluster start-up included).
    files
        The files written, by name.
    compute
        Summed compute time of this run's tasks, s (their workers' wall time in
        :func:`evaluate_batch`).
    tasks
        Tasks this run submitted.
    executor
        Where the designs were evaluated: ``"serial"`` or ``"dask"`` (what ``"auto"`` chose).
    """

    table: list[dict[str, Any]]
    front: list[int]
    evaluated: int
    skipped: int
    failed: int
    complete: bool
    elapsed: float
    files: dict[str, Path] = field(default_factory=dict)
    compute: float = 0.0
    tasks: int = 0
    executor: str = "serial"


def _check_manifest(spec: SweepSpec, out: Path, restart: bool) -> None:
    manifest = out / MANIFEST
    results = out / RESULTS_CSV
    if restart:
        for name in (RESULTS_CSV, RESULTS_PARQUET, PARETO_CSV):
            (out / name).unlink(missing_ok=True)
    elif manifest.exists():
        try:
            old = json.loads(manifest.read_text())
        except (OSError, ValueError):
            old = {}
        if old.get("fingerprint") != spec.fingerprint and results.exists():
            raise ScenarioError(
                str(manifest),
                "fingerprint",
                f"the results in {out} come from another sweep file (or its scenarios changed); "
                "use another output folder, or discard them with --restart (restart=True)",
            )
    elif results.exists():
        raise ScenarioError(
            str(results), "", f"{out} holds results without {MANIFEST}; use another output folder"
        )
    data = {
        "name": spec.name,
        "sweep_file": str(spec.path),
        "fingerprint": spec.fingerprint,
        "columns": list(spec.columns),
        "spec": spec.describe(),
    }
    tmp = manifest.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    os.replace(tmp, manifest)


@dataclass
class _Run:
    """The state of one run: the designs left, the counters, the results file."""

    spec: SweepSpec
    results: ResultsFile
    todo: deque[Design]
    total: int
    done: int
    failed: int
    progress: ProgressCallback | None
    sizer: BatchSizer
    compute: float = 0.0
    tasks: int = 0

    def take(self) -> list[Design]:
        """The next batch (empty when no design is left)."""
        n = min(len(self.todo), self.sizer.next_size(len(self.todo)))
        return [self.todo.popleft() for _ in range(n)]

    def record(
        self, rows: list[dict[str, Any]], seconds: float | None, cpu: float | None = None
    ) -> None:
        self.results.append(rows)
        if seconds is not None:
            self.compute += seconds
        if cpu is not None:
            self.sizer.record(len(rows), cpu)
        self.tasks += 1
        self.done += len(rows)
        self.failed += sum(r["status"] == "failed" for r in rows)
        self.report()

    def report(self) -> None:
        if self.progress is not None:
            self.progress(self.done, self.total, self.failed)


def run_sweep(
    spec: SweepSpec,
    out_dir: str | os.PathLike[str],
    *,
    executor: Executor = "dask",
    scheduler: str | None = None,
    n_workers: int | None = None,
    processes: bool = True,
    batch_size: int | str | None = None,
    designs: Sequence[Design] | None = None,
    progress: ProgressCallback | None = None,
    restart: bool = False,
) -> SweepOutcome:
    """Evaluate every design of ``spec`` not yet in ``out_dir``'s results; finalize when done.

    Parameters
    ----------
    spec
        The sweep (:func:`planner.app.sweep.load_sweep`).
    out_dir
        Output folder (created).
    executor
        ``"serial"`` (this process), ``"dask"``, or ``"auto"``: serially unless a local cluster
        would finish sooner (module docstring; with ``scheduler`` given, ``"dask"``).
    scheduler
        Address of an existing Dask scheduler; ``None`` starts a local cluster.
    n_workers
        Workers of the local cluster (default: this machine's cores).
    processes
        Local cluster with worker processes (default) or threads in this process.
    batch_size
        Designs per task, or ``"auto"`` (default ``spec.batch_size``; module docstring).
    designs
        Evaluate only these designs (default: all of the sweep), e.g. a subset.
    progress
        Called at the start and after each batch (:data:`ProgressCallback`).
    restart
        Discard previous results in ``out_dir`` first.

    Returns
    -------
    SweepOutcome

    Raises
    ------
    ScenarioError
        If ``out_dir`` holds the results of another sweep.
    SweepExecutionError
        If Dask is missing or the scheduler cannot be reached.
    PlannerError
        For a bad ``batch_size`` or ``executor``.
    """
    if executor not in ("serial", "dask", "auto"):
        raise PlannerError(f"executor must be 'serial', 'dask' or 'auto', got {executor!r}")
    if executor == "auto" and scheduler is not None:
        executor = "dask"
    size = spec.batch_size if batch_size is None else batch_size
    BatchSizer(size, 1)  # refuse a bad size before touching the folder
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    _check_manifest(spec, out, restart)
    results = ResultsFile(out / RESULTS_CSV, spec.columns)
    everything = sample_designs(spec)
    chosen = everything if designs is None else list(designs)
    before = {r["design_id"]: r for r in read_table(spec, results.path)}
    todo = deque(d for d in chosen if d.id not in before)
    skipped = len(chosen) - len(todo)
    failed_before = sum(1 for d in chosen if d.id in before and before[d.id]["status"] == "failed")
    evaluated = len(todo)

    run = _Run(
        spec, results, todo, len(chosen), skipped, failed_before, progress, BatchSizer(size, 1)
    )
    start = time.perf_counter()
    run.report()
    if executor == "auto":
        workers = n_workers or os.cpu_count() or 1
        executor = "dask" if _probe(run, workers) else "serial"
    if executor == "serial":
        while batch := run.take():
            run.record(*_timed_batch(spec, batch))
    elif todo:
        _run_dask(run, scheduler, n_workers, processes)
    elapsed = time.perf_counter() - start

    finished = results.finished_ids()
    complete = all(d.id in finished for d in everything)
    files = {"results": results.path, "manifest": out / MANIFEST}
    if complete:
        table, front, written = finalize(spec, out)
        files.update(written)
    else:
        table, front = read_table(spec, results.path), []
    failed = sum(r["status"] == "failed" for r in table)
    return SweepOutcome(
        table,
        front,
        evaluated,
        skipped,
        failed,
        complete,
        elapsed,
        files,
        run.compute,
        run.tasks,
        executor,
    )


def cluster_saves_time(remaining_s: float, workers: int) -> bool:
    """Whether a local cluster of ``workers`` finishes ``remaining_s`` of serial work sooner
    than this process: ``S + R / N < R`` with ``S`` = :data:`LOCAL_CLUSTER_START_S`."""
    if workers < 2:
        return False
    return LOCAL_CLUSTER_START_S + remaining_s / workers < remaining_s


def _probe(run: _Run, workers: int) -> bool:
    """Evaluate designs one by one in this process for :data:`AUTO_PROBE_S` (recording them);
    return whether the rest should go to a local cluster (:func:`cluster_saves_time`)."""
    walls: list[float] = []
    started = time.perf_counter()
    while run.todo and (not walls or time.perf_counter() - started < AUTO_PROBE_S):
        rows, seconds, cpu = _timed_batch(run.spec, [run.todo.popleft()])
        run.record(rows, seconds, cpu)
        walls.append(seconds)
    if not run.todo:
        return False
    # the first design also loads the compiled kernels: the median of several, else the least
    per_design = statistics.median(walls) if len(walls) >= 3 else min(walls)
    return cluster_saves_time(per_design * len(run.todo), workers)


def local_cluster(n_workers: int | None = None, processes: bool = True) -> Any:
    """Start the local Dask cluster :func:`run_sweep` runs on; the caller closes it.

    One single-threaded worker per core (or ``n_workers``), worker processes (or threads of
    this process with ``processes=False``), no dashboard, Dask's own log at CRITICAL only (a
    design's failure is recorded by the sweep, and a Ctrl-C while the workers start made their
    heartbeat log a connection traceback at ERROR on the way down), and
    :data:`LOCAL_CLUSTER_CONFIG`.

    Raises
    ------
    SweepExecutionError
        When Dask is not installed.
    """
    distributed = require_distributed()
    import dask

    with dask.config.set(LOCAL_CLUSTER_CONFIG):
        return distributed.LocalCluster(
            n_workers=n_workers or os.cpu_count() or 1,
            threads_per_worker=1,
            processes=processes,
            dashboard_address=":0",  # no dashboard; any free port for its HTTP server
            scheduler_kwargs={"dashboard": False},
            silence_logs=logging.CRITICAL,
        )


def _run_dask(run: _Run, scheduler: str | None, n_workers: int | None, processes: bool) -> None:
    distributed = require_distributed()
    import dask

    with dask.config.set(LOCAL_CLUSTER_CONFIG if scheduler is None else {}):
        _run_on(distributed, run, scheduler, n_workers, processes)


def _run_on(
    distributed: Any, run: _Run, scheduler: str | None, n_workers: int | None, processes: bool
) -> None:
    from .atomic import deferred_interrupt

    cluster = None
    try:
        if scheduler is None:
            with deferred_interrupt():  # Ctrl-C while it starts: close it, then stop
                cluster = local_cluster(n_workers, processes)
                client = distributed.Client(cluster)
        else:
            existing = _connected_client(distributed, scheduler)
            if existing is not None:  # this process is connected already: no new connection
                _submit_all(existing, distributed, run)
                return
            try:
                client = distributed.Client(scheduler, timeout=CONNECT_TIMEOUT)
            except (OSError, TimeoutError, ValueError, TypeError) as exc:
                raise SweepExecutionError(
                    f"cannot reach the Dask scheduler at {scheduler!r} ({exc}); check the "
                    "address (e.g. tcp://host:8786) or run without --scheduler for a local cluster"
                ) from None
        with client:
            _submit_all(client, distributed, run)
    finally:
        if cluster is not None:
            cluster.close()


def _connected_client(distributed: Any, scheduler: str) -> Any | None:
    """This process's default Dask client if it is connected to ``scheduler`` (a notebook or
    script that runs several sweeps on one cluster keeps its client), else ``None``. The
    caller does not close it."""
    try:
        client = distributed.default_client()
    except ValueError:  # no client in this process
        return None
    if client.status != "running" or client.scheduler is None:
        return None
    return client if client.scheduler.address == scheduler else None


def _submit_all(client: Any, distributed: Any, run: _Run) -> None:
    spec = run.spec
    threads = max(1, sum(client.nthreads().values()))
    run.sizer.threads = threads
    window = max(2, IN_FLIGHT_PER_THREAD * threads)
    spec_future = client.scatter(spec, broadcast=True, hash=False)
    token = uuid.uuid4().hex[:8]
    owner: dict[str, list[Design]] = {}
    count = 0

    def submit() -> Any:
        nonlocal count
        batch = run.take()
        if not batch:
            return None
        fut = client.submit(
            _timed_batch, spec_future, batch, key=f"sweep-{spec.fingerprint[:8]}-{token}-{count}"
        )
        count += 1
        owner[fut.key] = batch
        return fut

    # the first round: one task per thread, so every worker reports a cost before the rest
    first = [f for _ in range(min(window, threads)) if (f := submit()) is not None]
    queue = distributed.as_completed(first)
    in_flight = len(first)
    for fut in queue:
        in_flight -= 1
        batch = owner.pop(fut.key)
        try:
            rows, seconds, cpu = fut.result()
        except Exception as exc:  # the task itself was lost (worker died): record, go on
            rows, seconds, cpu = (
                _failed_rows(spec, batch, f"{type(exc).__name__}: {exc}"),
                None,
                None,
            )
        fut.release()
        run.record(rows, seconds, cpu)
        while in_flight < window and (nxt := submit()) is not None:
            queue.add(nxt)
            in_flight += 1
