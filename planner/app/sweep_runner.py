"""Running a design sweep: serially or on a Dask cluster, with a results file that resumes.

Execution
---------
The designs of a sweep (:func:`planner.app.sweep.sample_designs`) are cut into batches of
``batch_size`` designs; one batch is one task (:func:`evaluate_batch`), so the scheduling overhead
of a task (about a millisecond on ``dask.distributed``) is shared by the whole batch. The serial
executor runs the batches in this process; the ``"dask"`` executor submits them to a
``dask.distributed`` cluster: by default a :class:`distributed.LocalCluster` with one
single-threaded worker process per core of this machine, or an existing cluster given by its
scheduler address (``tcp://host:8786``; its workers need ``screwplan`` installed). At most a few
batches per worker thread are in flight at once, so a sweep of any size keeps memory bounded.

A design that fails (an invalid geometry, a numerical error) is recorded with its error and the
sweep goes on; a task lost with its worker records every design of its batch as failed.

Results and resuming
--------------------
Rows are appended to ``DIR/results.csv`` (flushed and synced) as batches arrive, in arrival order.
``DIR/sweep.json`` records the sweep's name and fingerprint (the sweep file and its scenarios).
Running the same sweep into the same ``DIR`` again skips every design already in the results
(failed ones included: rerun with ``restart=True``, or delete their rows, to retry them) and
evaluates the rest, so an interrupted sweep resumes where it stopped; a row cut short by the
interruption is dropped and evaluated again. A different sweep file is refused.

When every design has a row, :func:`finalize` rewrites ``results.csv`` sorted by design id
(atomically), writes ``results.parquet`` if ``pyarrow`` is installed, and ``pareto.csv``: the
designs on the Pareto front of the sweep's chosen scores (:func:`planner.app.sweep.pareto_front`).

Dask is an optional dependency (``pip install 'screwplan[sweep]'``), imported only when the
``"dask"`` executor is used.
"""

from __future__ import annotations

import csv
import io
import json
import logging
import math
import os
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from ..errors import PlannerError, ScenarioError
from .sweep import Design, SweepSpec, evaluate_design, pareto_front, sample_designs

__all__ = [
    "RESULTS_CSV",
    "ProgressCallback",
    "ResultsFile",
    "SweepExecutionError",
    "SweepOutcome",
    "evaluate_batch",
    "finalize",
    "read_table",
    "require_distributed",
    "run_sweep",
]

RESULTS_CSV = "results.csv"
RESULTS_PARQUET = "results.parquet"
PARETO_CSV = "pareto.csv"
MANIFEST = "sweep.json"

#: Batches in flight per worker thread on a cluster.
IN_FLIGHT_PER_THREAD = 3

#: How long to try to reach an existing scheduler (a Dask time string).
CONNECT_TIMEOUT = "10s"

#: ``progress(done, total, failed)``: designs with a row so far (skipped ones included), designs
#: in the sweep, failed designs so far.
ProgressCallback = Callable[[int, int, int], None]

Executor = Literal["serial", "dask"]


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


def _failed_rows(spec: SweepSpec, designs: Sequence[Design], error: str) -> list[dict[str, Any]]:
    rows = []
    for d in designs:
        row: dict[str, Any] = dict.fromkeys(spec.columns)
        row.update(design_id=d.id, status="failed", feasible=False)
        row.update({k: float(v) for k, v in d.values.items()})
        row.update(violations="", notes="", error=error)
        rows.append(row)
    return rows


# --------------------------------------------------------------------------------------------
# the results file


def _format(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return str(value)


class ResultsFile:
    """``results.csv`` of one sweep: the header, appended rows, and the ids already done.

    Parameters
    ----------
    path
        The CSV file (created with its header if missing).
    columns
        The sweep's columns (:attr:`planner.app.sweep.SweepSpec.columns`).

    Raises
    ------
    ScenarioError
        If the file exists with other columns.
    """

    def __init__(self, path: Path, columns: Sequence[str]) -> None:
        self.path = Path(path)
        self.columns = tuple(columns)
        if self.path.exists():
            self._drop_partial_line()
            with self.path.open(newline="") as fh:
                header = next(csv.reader(fh), None)
            if header is None:
                self._write_header()
            elif tuple(header) != self.columns:
                raise ScenarioError(
                    str(self.path),
                    "",
                    "these results have other columns than the sweep; use another output "
                    "folder or restart the sweep",
                )
        else:
            self._write_header()

    def _write_header(self) -> None:
        with self.path.open("w", newline="") as fh:
            csv.writer(fh).writerow(self.columns)

    def _drop_partial_line(self) -> None:
        """Cut a last line that an interruption left without its newline."""
        data = self.path.read_bytes()
        if data and not data.endswith(b"\n"):
            with self.path.open("r+b") as fh:
                fh.truncate(data.rfind(b"\n") + 1)

    def finished_ids(self) -> set[int]:
        """Ids of the designs that have a complete row.

        Raises
        ------
        ScenarioError
            Naming the file, the line and the column of a corrupted ``design_id`` cell.
        """
        return {_design_id(self.path, r) for r in self._raw_rows()}

    def _raw_rows(self) -> Iterator[dict[str, str]]:
        with self.path.open(newline="") as fh:
            reader = csv.DictReader(fh)
            for row in reader:
                if None in row or any(v is None for v in row.values()):
                    continue
                row[_LINE] = str(reader.line_num)
                yield row

    def append(self, rows: Sequence[dict[str, Any]]) -> None:
        """Append rows and push them to disk."""
        buf = io.StringIO()
        writer = csv.writer(buf)
        for row in rows:
            writer.writerow([_format(row[c]) for c in self.columns])
        with self.path.open("a", newline="") as fh:
            fh.write(buf.getvalue())
            fh.flush()
            os.fsync(fh.fileno())


#: Key under which :meth:`ResultsFile._raw_rows` passes the line number of a row.
_LINE = "\0line"


def _corrupted(path: Path, raw: dict[str, str], column: str, expected: str) -> ScenarioError:
    return ScenarioError(
        str(path),
        f"line {raw.get(_LINE, '?')}, column {column}",
        f"corrupted cell {raw[column]!r} (expected {expected}); fix or delete that row to resume, "
        "or rerun with --restart",
    )


def _design_id(path: Path, raw: dict[str, str]) -> int:
    try:
        value = int(raw["design_id"])
    except ValueError:
        raise _corrupted(path, raw, "design_id", "a non-negative integer") from None
    if value < 0:
        raise _corrupted(path, raw, "design_id", "a non-negative integer")
    return value


def _parse(spec: SweepSpec, raw: dict[str, str], path: Path = Path("results")) -> dict[str, Any]:
    row: dict[str, Any] = {}
    numeric = set(spec.parameter_names) | set(spec.score_names)
    for c in spec.columns:
        v = raw[c]
        if c == "design_id":
            row[c] = _design_id(path, raw)
        elif c == "feasible":
            if v not in ("true", "false"):
                raise _corrupted(path, raw, c, "true or false")
            row[c] = v == "true"
        elif c in numeric:
            try:
                row[c] = None if v == "" else float(v)
            except ValueError:
                raise _corrupted(path, raw, c, "a number or an empty cell") from None
        else:
            row[c] = v
    return row


def read_table(spec: SweepSpec, path: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """The rows of a results CSV, typed (ints, bools, floats or ``None``), sorted by id; the
    last row of a design wins if it appears twice.

    Raises
    ------
    ScenarioError
        Naming the file, the line and the column of a corrupted cell.
    """
    by_id: dict[int, dict[str, Any]] = {}
    for raw in ResultsFile(Path(path), spec.columns)._raw_rows():
        row = _parse(spec, raw, Path(path))
        by_id[row["design_id"]] = row
    return [by_id[k] for k in sorted(by_id)]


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
    """

    table: list[dict[str, Any]]
    front: list[int]
    evaluated: int
    skipped: int
    failed: int
    complete: bool
    elapsed: float
    files: dict[str, Path] = field(default_factory=dict)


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
    manifest.write_text(
        json.dumps(
            {
                "name": spec.name,
                "sweep_file": str(spec.path),
                "fingerprint": spec.fingerprint,
                "columns": list(spec.columns),
            },
            indent=2,
        )
        + "\n"
    )


def _batches(designs: Sequence[Design], size: int) -> list[list[Design]]:
    return [list(designs[i : i + size]) for i in range(0, len(designs), size)]


def run_sweep(
    spec: SweepSpec,
    out_dir: str | os.PathLike[str],
    *,
    executor: Executor = "dask",
    scheduler: str | None = None,
    n_workers: int | None = None,
    processes: bool = True,
    batch_size: int | None = None,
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
        ``"serial"`` (this process) or ``"dask"``.
    scheduler
        Address of an existing Dask scheduler; ``None`` starts a local cluster.
    n_workers
        Workers of the local cluster (default: this machine's cores).
    processes
        Local cluster with worker processes (default) or threads in this process.
    batch_size
        Designs per task (default ``spec.batch_size``).
    designs
        Evaluate only these designs (default: all of the sweep), e.g. a subset.
    progress
        Called after each batch (:data:`ProgressCallback`).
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
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    _check_manifest(spec, out, restart)
    results = ResultsFile(out / RESULTS_CSV, spec.columns)
    everything = sample_designs(spec)
    chosen = everything if designs is None else list(designs)
    done = results.finished_ids()
    todo = [d for d in chosen if d.id not in done]
    skipped = len(chosen) - len(todo)
    size = int(batch_size or spec.batch_size)
    if size < 1:
        raise PlannerError(f"batch_size must be a positive integer, got {batch_size!r}")
    batches = _batches(todo, size)
    counter = {"done": skipped, "failed": 0}

    def record(rows: list[dict[str, Any]]) -> None:
        results.append(rows)
        counter["done"] += len(rows)
        counter["failed"] += sum(r["status"] == "failed" for r in rows)
        if progress is not None:
            progress(counter["done"], len(chosen), counter["failed"])

    start = time.perf_counter()
    if progress is not None:
        progress(counter["done"], len(chosen), 0)
    if executor == "serial":
        for batch in batches:
            record(evaluate_batch(spec, batch))
    elif executor == "dask":
        if batches:
            _run_dask(spec, batches, record, scheduler, n_workers, processes)
    else:
        raise PlannerError(f"executor must be 'serial' or 'dask', got {executor!r}")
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
    return SweepOutcome(table, front, len(todo), skipped, failed, complete, elapsed, files)


def _run_dask(
    spec: SweepSpec,
    batches: list[list[Design]],
    record: Callable[[list[dict[str, Any]]], None],
    scheduler: str | None,
    n_workers: int | None,
    processes: bool,
) -> None:
    from .atomic import deferred_interrupt

    distributed = require_distributed()
    cluster = None
    try:
        if scheduler is None:
            with deferred_interrupt():  # Ctrl-C while it starts: close it, then stop
                cluster = distributed.LocalCluster(
                    n_workers=n_workers or os.cpu_count() or 1,
                    threads_per_worker=1,
                    processes=processes,
                    dashboard_address=None,
                    silence_logs=logging.ERROR,
                )
                client = distributed.Client(cluster)
        else:
            try:
                client = distributed.Client(scheduler, timeout=CONNECT_TIMEOUT)
            except (OSError, TimeoutError, ValueError, TypeError) as exc:
                raise SweepExecutionError(
                    f"cannot reach the Dask scheduler at {scheduler!r} ({exc}); check the "
                    "address (e.g. tcp://host:8786) or run without --scheduler for a local cluster"
                ) from None
        with client:
            _submit_all(client, distributed, spec, batches, record)
    finally:
        if cluster is not None:
            cluster.close()


def _submit_all(
    client: Any,
    distributed: Any,
    spec: SweepSpec,
    batches: list[list[Design]],
    record: Callable[[list[dict[str, Any]]], None],
) -> None:
    threads = max(1, sum(client.nthreads().values()))
    window = max(2, IN_FLIGHT_PER_THREAD * threads)
    spec_future = client.scatter(spec, broadcast=True, hash=False)
    pending = iter(enumerate(batches))
    owner: dict[str, list[Design]] = {}

    def submit(i: int, batch: list[Design]) -> Any:
        fut = client.submit(
            evaluate_batch, spec_future, batch, key=f"sweep-batch-{i}-{spec.fingerprint[:12]}"
        )
        owner[fut.key] = batch
        return fut

    first = []
    for _ in range(window):
        nxt = next(pending, None)
        if nxt is None:
            break
        first.append(submit(*nxt))
    queue = distributed.as_completed(first)
    for fut in queue:
        batch = owner.pop(fut.key)
        try:
            rows = fut.result()
        except Exception as exc:  # the task itself was lost (worker died): record, go on
            rows = _failed_rows(spec, batch, f"{type(exc).__name__}: {exc}")
        fut.release()
        record(rows)
        nxt = next(pending, None)
        if nxt is not None:
            queue.add(submit(*nxt))


# --------------------------------------------------------------------------------------------
# the final table


def _finite(row: dict[str, Any], names: Sequence[str]) -> bool:
    return all(row[n] is not None and math.isfinite(row[n]) for n in names)


def front_ids(spec: SweepSpec, table: Sequence[dict[str, Any]]) -> list[int]:
    """Ids of the rows on the Pareto front of ``spec.pareto`` among the evaluated, feasible rows
    with finite values of those scores."""
    names = spec.pareto
    candidates = [r for r in table if r["status"] == "ok" and r["feasible"] and _finite(r, names)]
    if not candidates:
        return []
    values = np.array([[r[n] for n in names] for r in candidates], dtype=float)
    mask = pareto_front(values, spec.senses())
    return [r["design_id"] for r, on in zip(candidates, mask, strict=True) if on]


def _write_csv(path: Path, columns: Sequence[str], rows: Sequence[dict[str, Any]]) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    with tmp.open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(columns)
        for row in rows:
            writer.writerow([_format(row[c]) for c in columns])
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def _write_parquet(spec: SweepSpec, path: Path, table: Sequence[dict[str, Any]]) -> bool:
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return False
    data = {c: [r[c] for r in table] for c in spec.columns}
    numeric = set(spec.parameter_names) | set(spec.score_names)
    types = {
        c: pa.int64()
        if c == "design_id"
        else pa.bool_()
        if c == "feasible"
        else pa.float64()
        if c in numeric
        else pa.string()
        for c in spec.columns
    }
    arrays = [pa.array(data[c], type=types[c]) for c in spec.columns]
    pq.write_table(pa.Table.from_arrays(arrays, names=list(spec.columns)), path)
    return True


def finalize(
    spec: SweepSpec, out_dir: str | os.PathLike[str]
) -> tuple[list[dict[str, Any]], list[int], dict[str, Path]]:
    """Sort the results by id, write Parquet (if ``pyarrow``) and the Pareto front.

    Returns
    -------
    table, front, files
        The sorted rows, the ids on the front and the files written.
    """
    out = Path(out_dir)
    table = read_table(spec, out / RESULTS_CSV)
    _write_csv(out / RESULTS_CSV, spec.columns, table)
    front = front_ids(spec, table)
    on_front = set(front)
    first = spec.pareto[0]
    rows = sorted((r for r in table if r["design_id"] in on_front), key=lambda r: r[first])
    _write_csv(out / PARETO_CSV, spec.columns, rows)
    files = {"results": out / RESULTS_CSV, "pareto": out / PARETO_CSV}
    if _write_parquet(spec, out / RESULTS_PARQUET, table):
        files["parquet"] = out / RESULTS_PARQUET
    return table, front, files
