"""``screwplan sweep SWEEP.toml -o DIR``: the command-line front of :mod:`planner.app.sweep_runner`.

Registered by :func:`planner.app.cli.build_parser` through :func:`add_sweep_parser`. Exit codes as
the rest of ``screwplan``: 0 done (failed designs are recorded in the table, not an error), 1
every design failed, 2 bad input (a sweep or scenario file, or an argument; the message names
the file and the key) or the sweep could not run (Dask missing, scheduler unreachable).

``screwplan sweep --report DIR`` evaluates nothing: it writes the Pareto front of the rows
already in ``DIR/results.csv`` (a sweep may still be appending to it) as ``pareto.csv`` and the
plots, and prints it.
"""

from __future__ import annotations

import argparse
import logging
import os
from pathlib import Path
from typing import Any

from ._cli_common import EXIT_FAILED, EXIT_OK, BadInputError, console, err, output_dir, slug

__all__ = ["add_sweep_parser", "run_sweep_command"]


def add_sweep_parser(sub: Any) -> argparse.ArgumentParser:
    """Add the ``sweep`` subcommand to ``screwplan``'s subparsers."""
    p = sub.add_parser(
        "sweep",
        help="evaluate a design sweep (on Dask); results table, Pareto front and plots",
        description="Evaluate every design of a sweep file on a local Dask cluster, an "
        "existing one (--scheduler) or serially (by default: serially when the sweep is too "
        "small for a cluster's start-up to pay off); write results.csv (and results.parquet with "
        "pyarrow), pareto.csv and plots. Rerun the same command to resume an interrupted sweep.",
    )
    p.add_argument("sweep", type=Path, metavar="SWEEP", nargs="?", help="the sweep file (.toml)")
    p.add_argument(
        "--report",
        type=Path,
        default=None,
        metavar="DIR",
        help="write the front (pareto.csv) and plots of the results in DIR so far (also of a "
        "sweep still running); evaluates nothing",
    )
    p.add_argument(
        "-o",
        "--output",
        type=Path,
        default=None,
        metavar="DIR",
        help="output folder (default ./screwplan-out/sweep-<name>/); rerun into it to resume",
    )
    p.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="address of an existing Dask scheduler (e.g. tcp://host:8786)",
    )
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        metavar="N",
        help="worker processes of a local cluster (default: this machine's cores); without "
        "--workers, --serial or --scheduler the sweep runs serially when a local cluster's "
        "start-up would cost more than it saves",
    )
    p.add_argument("--serial", action="store_true", help="run in this process, without Dask")
    p.add_argument(
        "--batch-size",
        default=None,
        metavar="N",
        help="designs per task, or 'auto' (sized from the measured cost; default: the file's)",
    )
    p.add_argument("--restart", action="store_true", help="discard earlier results in DIR")
    p.add_argument("--no-plots", action="store_true", help="do not write PNG plots")
    # an interrupted sweep keeps the rows it has (it resumes); its own message says where
    p.set_defaults(func=run_sweep_command, interrupted="interrupted")
    return p


def run_sweep_command(args: argparse.Namespace) -> int:
    """Run ``screwplan sweep`` with parsed arguments; return the exit code.

    Raises
    ------
    BadInputError, ScenarioError
        On a bad argument or sweep file; :func:`planner.app.cli.main` reports them with exit code 2.
    """
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from .sweep import load_sweep
    from .sweep_runner import Executor, SweepExecutionError, run_sweep

    # The command reports every failure itself; a Ctrl-C while the local cluster starts or
    # scatters left Dask's in-process scheduler with an unretrieved task error, which asyncio
    # logged with a traceback on the way out.
    logging.getLogger("asyncio").setLevel(logging.CRITICAL)
    if args.report is not None:
        if args.sweep is not None:
            raise BadInputError("--report DIR reads the results in DIR; drop the sweep file")
        return _report_command(args)
    if args.sweep is None:
        raise BadInputError("give a sweep file (screwplan sweep SWEEP.toml) or --report DIR")
    if args.workers is not None and args.workers < 1:
        raise BadInputError(f"--workers: expected a positive number of workers, got {args.workers}")
    batch_size = _batch_size(args.batch_size)
    if args.serial and (args.scheduler or args.workers):
        raise BadInputError("--serial runs without Dask; drop --scheduler/--workers or --serial")
    if args.scheduler:
        _check_scheduler_address(args.scheduler)
    spec = load_sweep(args.sweep)
    out = output_dir(args.output or Path("screwplan-out") / f"sweep-{slug(spec.name, 'sweep')}")

    stdout = console()
    executor: Executor = (
        "serial" if args.serial else "dask" if args.scheduler or args.workers else "auto"
    )
    progress = Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TextColumn("{task.completed}/{task.total} designs"),
        TextColumn("{task.fields[failed]} failed"),
        TimeElapsedColumn(),
        console=console(stderr=True),
    )
    with progress:
        task = progress.add_task(f"sweep {spec.name}", total=None, failed=0)

        def report(done: int, total: int, failed: int) -> None:
            progress.update(task, completed=done, total=total, failed=failed)

        try:
            outcome = run_sweep(
                spec,
                out,
                executor=executor,
                scheduler=args.scheduler,
                n_workers=args.workers,
                batch_size=batch_size,
                progress=report,
                restart=args.restart,
            )
        except KeyboardInterrupt:
            err(f"the results so far are in {out}; rerun the same command to resume")
            raise
        except SweepExecutionError as exc:  # no Dask, or the scheduler unusable: exit 2
            raise BadInputError(str(exc)) from None

    where = (
        "serially"
        if outcome.executor == "serial"
        else f"on {args.scheduler}"
        if args.scheduler
        else f"on a local Dask cluster ({args.workers or os.cpu_count()} workers)"
    )
    if executor == "auto" and outcome.executor == "serial" and outcome.evaluated:
        where += " (too small for a local cluster to pay off; --workers N uses one)"
    rate = outcome.evaluated / outcome.elapsed if outcome.elapsed > 0 else 0.0
    per = f", {outcome.compute / outcome.evaluated:.3f} s per design" if outcome.evaluated else ""
    stdout.print(
        f"{spec.name}: {outcome.evaluated} designs evaluated {where} in {outcome.elapsed:.1f} s "
        f"({rate:.1f} designs/s{per}, {outcome.tasks} tasks), {outcome.skipped} already done"
    )
    _print_counts(stdout, spec, outcome.table)
    if not args.no_plots and outcome.table:
        outcome.files.update(_plots(spec, outcome, out))
    _print_front(stdout, spec, outcome.table, outcome.front, outcome.files.get("pareto"))
    stdout.print("wrote " + ", ".join(str(p) for p in outcome.files.values()))
    ok = [r for r in outcome.table if r["status"] == "ok"]
    if outcome.table and not ok:
        err("every design failed; see the error column of " + str(outcome.files["results"]))
        return EXIT_FAILED
    return EXIT_OK


def _batch_size(text: str | None) -> int | str | None:
    if text is None or text == "auto":
        return text
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise BadInputError(f"--batch-size: expected a positive integer or 'auto', got {text!r}")
    return value


def _report_command(args: argparse.Namespace) -> int:
    from .sweep_results import write_report

    summary, table, front, files = write_report(args.report, plots=not args.no_plots)
    stdout = console()
    _print_counts(stdout, summary, table)
    _print_front(stdout, summary, table, front, files.get("pareto"))
    stdout.print("wrote " + ", ".join(str(p) for p in files.values()))
    return EXIT_OK


def _print_counts(console: Any, spec: Any, table: list[dict[str, Any]]) -> None:
    """Scored / feasible / failed counts, failures grouped by reason, infinite scores."""
    from .sweep_results import failure_groups, infinite_counts

    failed = sum(1 for r in table if r["status"] == "failed")
    feasible = sum(1 for r in table if r["status"] == "ok" and r["feasible"])
    console.print(
        f"{len(table)} designs with a row: {len(table) - failed} scored, {feasible} hold every "
        f"constraint, {failed} failed"
    )
    for reason, n in failure_groups(table)[:8]:
        console.print(f"  failed x{n}: {reason}")
    for name, n in infinite_counts(spec, table).items():
        console.print(f"  {name} = inf for {n} designs (a task they cannot perform; see notes)")


def _check_scheduler_address(address: str) -> None:
    """Refuse a malformed ``--scheduler`` address before any work (a ``tcp``/``tls`` address
    needs a host and a port); without Dask installed the run itself reports that."""
    try:
        from distributed.comm.addressing import parse_address, parse_host_port
    except ImportError:
        return
    try:
        scheme, location = parse_address(address)
        if scheme in ("tcp", "tls"):
            parse_host_port(location)
    except (ValueError, TypeError) as exc:
        raise BadInputError(
            f"--scheduler {address!r}: not a scheduler address ({exc}); expected e.g. "
            "tcp://host:8786"
        ) from None


def _plots(spec: Any, outcome: Any, out: Path) -> dict[str, Path]:
    from . import plots
    from .sweep_plots import parameters_figure, pareto_figure

    return {
        "pareto_plot": plots.save(
            pareto_figure(spec, outcome.table, outcome.front), out / "pareto.png"
        ),
        "parameters_plot": plots.save(
            parameters_figure(spec, outcome.table, outcome.front), out / "parameters.png"
        ),
    }


def _print_front(
    console: Any,
    spec: Any,
    table: list[dict[str, Any]],
    front: list[int],
    where: Any,
    limit: int = 15,
) -> None:
    from rich.table import Table

    if not front:
        feasible = sum(1 for r in table if r["status"] == "ok" and r["feasible"])
        console.print(f"no Pareto front: {feasible} designs hold every constraint")
        return
    on = set(front)
    rows = [r for r in table if r["design_id"] in on]
    first = spec.pareto[0]
    rows.sort(key=lambda r: r[first], reverse=spec.senses()[0] == "max")
    out = Table(title=f"Pareto front: {len(rows)} designs (best {first} first)")
    out.add_column("design", justify="right")
    params = list(spec.swept_names)
    for name in (*params, *spec.pareto):
        out.add_column(name, justify="right")
    for r in rows[:limit]:
        out.add_row(str(r["design_id"]), *(f"{r[c]:.4g}" for c in (*params, *spec.pareto)))
    console.print(out)
    if len(rows) > limit:
        console.print(f"... and {len(rows) - limit} more in {where}")
