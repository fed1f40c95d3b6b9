"""The results of a design sweep: the appended CSV, the typed table, the front and the report.

``DIR/results.csv`` is appended to (flushed and synced) as batches arrive, in arrival order; a
line cut short by an interruption (no newline) is dropped on the next open. :func:`read_table`
types it (ints, bools, floats or ``None``). When every design has a row, :func:`finalize`
rewrites it sorted by design id (atomically), writes ``results.parquet`` (with ``pyarrow``:
typed columns, the sweep's description as JSON under the schema metadata key
:data:`PARQUET_METADATA_KEY`) and ``pareto.csv``. :func:`write_report` writes the front as a
table and plots from whatever complete rows a results file holds, also while the sweep runs.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from collections import Counter
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ScenarioError
from .sweep import failure_reason, pareto_front
from .sweep_spec import SweepSpec, SweepSummary

__all__ = [
    "MANIFEST",
    "PARETO_CSV",
    "PARQUET_METADATA_KEY",
    "RESULTS_CSV",
    "RESULTS_PARQUET",
    "ResultsFile",
    "failure_groups",
    "finalize",
    "front_ids",
    "read_manifest",
    "read_table",
    "write_report",
]

RESULTS_CSV = "results.csv"
RESULTS_PARQUET = "results.parquet"
PARETO_CSV = "pareto.csv"
MANIFEST = "sweep.json"

#: Schema metadata key of ``results.parquet`` holding the sweep's description (JSON).
PARQUET_METADATA_KEY = b"screwplan.sweep"

#: A sweep or its summary: what reading a table and taking its front need.
SpecLike = SweepSpec | SweepSummary


# --------------------------------------------------------------------------------------------
# the results file


def _format(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    # one row is one line: a cut line is then always the last one, and is dropped
    return " ".join(str(value).splitlines())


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
        return {_design_id(self.path, r) for r in _raw_rows(self.path)}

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


#: Key under which :func:`_raw_rows` passes the line number of a row.
_LINE = "\0line"


def _raw_rows(path: Path) -> Iterator[dict[str, str]]:
    """The complete rows of a results CSV (a last line without its newline, being written or
    cut by an interruption, is not read; the file is not changed)."""
    data = path.read_bytes()
    text = data[: data.rfind(b"\n") + 1].decode("utf-8", errors="replace")
    reader = csv.DictReader(io.StringIO(text, newline=""))
    for row in reader:
        if None in row or any(v is None for v in row.values()):
            continue
        row[_LINE] = str(reader.line_num)
        yield row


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


def _parse(spec: SpecLike, raw: dict[str, str], path: Path = Path("results")) -> dict[str, Any]:
    row: dict[str, Any] = {}
    numeric = set(spec.numeric_columns)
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


def read_table(
    spec: SpecLike, path: str | os.PathLike[str], repair: bool = True
) -> list[dict[str, Any]]:
    """The rows of a results CSV, typed (ints, bools, floats or ``None``), sorted by id; the
    last row of a design wins if it appears twice.

    ``repair``: open it as :class:`ResultsFile` does (cut a partial last line, check the
    header); without, only read its complete lines (a file a running sweep appends to).

    Raises
    ------
    ScenarioError
        Naming the file, the line and the column of a corrupted cell; for other columns.
    """
    path = Path(path)
    if repair:
        ResultsFile(path, spec.columns)
    else:
        with path.open(newline="") as fh:
            header = next(csv.reader(fh), None)
        if header is not None and tuple(header) != tuple(spec.columns):
            raise ScenarioError(str(path), "", "these results have other columns than the sweep")
    by_id: dict[int, dict[str, Any]] = {}
    for raw in _raw_rows(path):
        row = _parse(spec, raw, path)
        by_id[row["design_id"]] = row
    return [by_id[k] for k in sorted(by_id)]


# --------------------------------------------------------------------------------------------
# the final table


def _finite(row: dict[str, Any], names: Sequence[str]) -> bool:
    return all(row[n] is not None and math.isfinite(row[n]) for n in names)


def front_ids(spec: SpecLike, table: Sequence[dict[str, Any]]) -> list[int]:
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
    numeric = set(spec.numeric_columns)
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
    arrays = [pa.array([r[c] for r in table], type=types[c]) for c in spec.columns]
    meta = {PARQUET_METADATA_KEY: json.dumps(spec.describe()).encode()}
    schema = pa.schema([pa.field(c, types[c]) for c in spec.columns], metadata=meta)
    tmp = path.with_suffix(path.suffix + ".tmp")
    pq.write_table(pa.Table.from_arrays(arrays, schema=schema), tmp)
    os.replace(tmp, path)
    return True


def _front_rows(spec: SpecLike, table: Sequence[dict[str, Any]], front: Sequence[int]) -> list:
    on_front = set(front)
    first = spec.pareto[0]
    best_first = spec.senses([first])[0] == "max"
    rows = [r for r in table if r["design_id"] in on_front]
    return sorted(rows, key=lambda r: (-r[first] if best_first else r[first], r["design_id"]))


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
    _write_csv(out / PARETO_CSV, spec.columns, _front_rows(spec, table, front))
    files = {"results": out / RESULTS_CSV, "pareto": out / PARETO_CSV}
    if _write_parquet(spec, out / RESULTS_PARQUET, table):
        files["parquet"] = out / RESULTS_PARQUET
    return table, front, files


# --------------------------------------------------------------------------------------------
# summaries and the report


def failure_groups(table: Sequence[dict[str, Any]]) -> list[tuple[str, int]]:
    """Failed designs grouped by :func:`~planner.app.sweep.failure_reason`, most common first."""
    counts = Counter(failure_reason(r["error"]) for r in table if r["status"] == "failed")
    return sorted(counts.items(), key=lambda kv: (-kv[1], kv[0]))


def infinite_counts(spec: SpecLike, table: Sequence[dict[str, Any]]) -> dict[str, int]:
    """Per score, the evaluated designs that score ``inf`` on it (a task they cannot do)."""
    out = {}
    for name in spec.score_names:
        n = sum(
            1
            for r in table
            if r["status"] == "ok" and r[name] is not None and not math.isfinite(r[name])
        )
        if n:
            out[name] = n
    return out


def read_manifest(out_dir: str | os.PathLike[str]) -> SweepSummary:
    """The :class:`~planner.app.sweep_spec.SweepSummary` recorded in ``DIR/sweep.json``.

    Raises
    ------
    ScenarioError
        When the folder holds no sweep results (or the manifest is unreadable or too old).
    """
    path = Path(out_dir) / MANIFEST
    try:
        data = json.loads(path.read_text())
        return SweepSummary.from_description(data["spec"])
    except FileNotFoundError:
        raise ScenarioError(
            str(path), "", "no sweep results here; give the -o folder of a screwplan sweep run"
        ) from None
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ScenarioError(
            str(path), "spec", f"not a readable sweep manifest ({type(exc).__name__}: {exc})"
        ) from None


def write_report(
    out_dir: str | os.PathLike[str], plots: bool = True
) -> tuple[SweepSummary, list[dict[str, Any]], list[int], dict[str, Path]]:
    """The front of the complete rows of ``DIR/results.csv`` so far, as ``pareto.csv`` and (with
    ``plots``) ``pareto.png`` and ``parameters.png``, written atomically; the file may still be
    appended to by a running sweep (its unfinished last line is not read).

    Returns
    -------
    summary, table, front, files

    Raises
    ------
    ScenarioError
        No manifest or results in ``DIR``, or a corrupted cell (naming line and column).
    """
    from .atomic import OutputSet

    out = Path(out_dir)
    summary = read_manifest(out)
    results = out / RESULTS_CSV
    if not results.is_file():
        raise ScenarioError(str(results), "", "no results yet; the sweep has written no row")
    table = read_table(summary, results, repair=False)
    front = front_ids(summary, table)
    files: dict[str, Path] = {}
    with OutputSet(out) as staged:
        tmp = staged.path(PARETO_CSV)
        _write_csv(tmp, summary.columns, _front_rows(summary, table, front))
        files["pareto"] = staged.final(tmp)
        if plots and table:
            from . import plots as plotting
            from .sweep_plots import parameters_figure, pareto_figure

            for name, fig in (
                ("pareto.png", pareto_figure(summary, table, front)),
                ("parameters.png", parameters_figure(summary, table, front)),
            ):
                files[name.removesuffix(".png") + "_plot"] = staged.final(
                    plotting.save(fig, staged.path(name))
                )
    return summary, table, front, files
