"""The ``screwplan`` command.

::

    screwplan bench [SCENARIO ...] [-o DIR]   plan, time and track scenarios (all shipped ones by
                                              default); summary table, Markdown/JSON report, plots
    screwplan plan SCENARIO [-o DIR]          the setpoints (CSV, NPZ, JointTrajectory YAML/JSON)
                                              with plots; --animate adds animation.gif
    screwplan track SCENARIO [-o DIR]         plan, then the closed-loop simulation: setpoints,
                                              the per-tick log tracking.npz, plots (--animate)
    screwplan analyze SCENARIO [-o DIR]       margin maps over tilts, height-tilt and x-y
    screwplan export-c SCENARIO [-o DIR]      C code of the robot's IK, Jacobians and margins
    screwplan list                            the shipped scenarios
    screwplan sweep SWEEP [-o DIR]            a design sweep on Dask (planner.app.sweep_cli)
    screwplan --version

SCENARIO is a scenario file or the name of a shipped one: its file stem (``pick_and_place``, as
``screwplan list`` prints it) or its ``[scenario] name`` (``pick-and-place``).

Exit codes: 0 done; 1 planning or tracking failed, or the closed loop missed
``[controller] tracking_tolerance_m`` (the reason is printed); 2 bad input (a scenario file or an
argument; the message names the file and the key) or an unusable environment (unwritable output
folder, full disk, missing QP solver), in one line, never with a traceback; 130 interrupted.

Outputs are written atomically (:class:`planner.app.atomic.OutputSet`): an interrupted or failed
run leaves the previous outputs complete, a finished one replaces them all.

The shipped scenarios are found in ``<repository>/scenarios`` next to the ``planner`` package
(an editable install from the repository) or in ``$SCREWPLAN_SCENARIOS``.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

from ..errors import InvalidArgumentError, ScenarioError
from ..sizes import MAX_EXPORT_SAMPLES, MAX_RATE_HZ, check_allocation
from ._cli_common import (
    EXIT_FAILED,
    EXIT_OK,
    EXIT_USAGE,
    BadInputError,
    err,
    output_dir,
    slug,
    unique_slugs,
)
from ._cli_common import console as _console
from .atomic import OutputSet, describe_os_error
from .interrupts import interrupt_handling
from .report import ScenarioResult, dump_json

__all__ = ["EXIT_FAILED", "EXIT_OK", "EXIT_USAGE", "build_parser", "main"]

DEFAULT_OUT = Path("screwplan-out")


def version() -> str:
    """The installed version of the ``screwplan`` distribution (``unknown`` when not
    installed)."""
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as dist_version

    try:
        return dist_version("screwplan")
    except PackageNotFoundError:
        return "unknown"


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``screwplan``."""
    parser = argparse.ArgumentParser(
        prog="screwplan",
        description=(
            "Plan, time, track and analyse motions of parallel manipulators from scenario files "
            "(reciprocal-screw kinematics, CasADi/IPOPT trajectory optimisation, QP "
            "resolved-rate control)."
        ),
        epilog="SCENARIO: a scenario file or a shipped scenario's name (see `screwplan list`). "
        "Exit codes: 0 done, 1 planning or tracking failed, 2 bad input.",
    )
    parser.add_argument("--version", action="version", version=f"screwplan {version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    def common(p: argparse.ArgumentParser, out_help: str) -> None:
        p.add_argument("-o", "--output", type=Path, default=None, metavar="DIR", help=out_help)
        p.add_argument(
            "--quick",
            action="store_true",
            help="fewer knots and path samples (smoke tests; figures are less accurate)",
        )
        p.add_argument("--no-plots", action="store_true", help="do not write PNG plots")

    def animate(p: argparse.ArgumentParser) -> None:
        p.add_argument(
            "--animate",
            nargs="?",
            type=int,
            const=48,
            default=None,
            metavar="FRAMES",
            help="also write a GIF animation of the motion, FRAMES frames (default 48), and an "
            "MP4 when ffmpeg is present",
        )

    p = sub.add_parser(
        "bench",
        help="plan, time and track scenarios; summary table, report and plots",
        description="Run every given scenario (default: all shipped ones) through the planner "
        "and the closed-loop controller; print a summary table and write report.md, "
        "report.json and plots to the output folder.",
    )
    p.add_argument(
        "scenarios", nargs="*", type=Path, metavar="SCENARIO", help="scenario files or names"
    )
    common(p, f"output folder (default ./{DEFAULT_OUT}/)")
    p.add_argument("--no-track", action="store_true", help="skip the closed-loop simulation")
    p.set_defaults(func=_cmd_bench)

    p = sub.add_parser("plan", help="plan one scenario; setpoint files and plots")
    p.add_argument("scenario", type=Path, metavar="SCENARIO")
    common(p, f"output folder (default ./{DEFAULT_OUT}/<name>/)")
    p.add_argument(
        "--rate", type=float, default=None, metavar="HZ", help="rate of the setpoint files"
    )
    animate(p)
    p.set_defaults(func=_cmd_plan)

    p = sub.add_parser("track", help="plan one scenario, then simulate the closed loop")
    p.add_argument("scenario", type=Path, metavar="SCENARIO")
    common(p, f"output folder (default ./{DEFAULT_OUT}/<name>/)")
    animate(p)
    p.set_defaults(func=_cmd_track)

    p = sub.add_parser(
        "export-c",
        help="C code of the scenario robot's kinematics (CasADi code generation)",
        description="Write <model>.c, <model>.h and an example main.c with the inverse "
        "kinematics, Jacobians, margins and margin gradients of the scenario's robot.",
    )
    p.add_argument("scenario", type=Path, metavar="SCENARIO")
    p.add_argument(
        "-o", "--output", type=Path, default=None, metavar="DIR",
        help=f"output folder (default ./{DEFAULT_OUT}/<name>/c/)",
    )  # fmt: skip
    p.set_defaults(func=_cmd_export_c)

    p = sub.add_parser(
        "analyze",
        help="margin maps of a scenario's robot: over its tilts, height and tilt, and x-y",
        description="Inverse and forward margin maps through the start pose: tilt about x by "
        "tilt about y at the start height, height by tilt about x, and an x-y slice where "
        "something changes on it (the margins, or the reach within finite travel limits).",
    )
    p.add_argument("scenario", type=Path, metavar="SCENARIO")
    p.add_argument("-o", "--output", type=Path, default=None, metavar="DIR")
    p.add_argument("--resolution", type=int, default=121, metavar="N", help="grid cells per side")
    p.add_argument("--no-plots", action="store_true", help="do not write PNG plots")
    p.set_defaults(func=_cmd_analyze)

    from .sweep_cli import add_sweep_parser

    add_sweep_parser(sub)

    p = sub.add_parser("list", help="list the shipped scenarios")
    p.set_defaults(func=_cmd_list)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``screwplan`` with ``argv`` (default ``sys.argv[1:]``); return the exit code."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse: --help (0) or a usage error (2)
        return int(exc.code or 0)
    from .pipeline import is_failure

    try:
        with interrupt_handling():
            return args.func(args)
    except (ScenarioError, BadInputError) as exc:
        err(f"bad input: {exc}")
        return EXIT_USAGE
    except KeyboardInterrupt:
        err(getattr(args, "interrupted", "interrupted; the previous outputs are unchanged"))
        return 130
    except OSError as exc:  # the file system (outputs): unusable environment
        err(f"cannot write: {describe_os_error(exc)}")
        return EXIT_USAGE
    except Exception as exc:
        if is_failure(exc):
            err(f"failed: {type(exc).__name__}: {exc}")
            return EXIT_FAILED
        raise


# --------------------------------------------------------------------------------------------
# helpers


def _output_dir(args: argparse.Namespace, default: Path) -> Path:
    return output_dir(args.output if args.output is not None else default)


def scenario_path(arg: Path) -> Path:
    """The scenario file ``arg`` names: the file itself when it exists or looks like a path (a
    folder separator or a ``.toml`` suffix); otherwise a shipped scenario whose file stem or
    ``[scenario] name`` is ``arg`` (``-`` and ``_`` alike).

    Raises
    ------
    BadInputError
        For a name that is no shipped scenario (listing the names).
    """
    text = str(arg)
    if arg.exists() or arg.suffix == ".toml" or "/" in text or "\\" in text:
        return arg
    from .scenario import load_scenario, shipped_scenarios

    key = text.replace("-", "_").lower()
    shipped = shipped_scenarios()
    for path in shipped:
        if path.stem.replace("-", "_").lower() == key:
            return path
    for path in shipped:
        name = load_scenario(path, check_poses=False).name
        if name.replace("-", "_").lower() == key:
            return path
    names = ", ".join(p.stem for p in shipped)
    raise BadInputError(f"{text}: no such scenario file or shipped scenario (shipped: {names})")


def _frames(n: int) -> int:
    if not 2 <= n <= 2000:
        raise BadInputError(f"--animate: expected 2 to 2000 frames, got {n}")
    return n


def _load(path: Path, quick: bool = False) -> Any:
    from .scenario import load_scenario

    scenario = load_scenario(scenario_path(path))
    return scenario.quick() if quick else scenario


# --------------------------------------------------------------------------------------------
# commands


def _cmd_list(args: argparse.Namespace) -> int:
    from .scenario import load_scenario, scenarios_dir, shipped_scenarios

    console = _console()
    console.print(f"shipped scenarios in {scenarios_dir()}:")
    for path in shipped_scenarios():
        s = load_scenario(path, check_poses=False)
        console.print(f"  {path.name:32s} {s.description}")
    return EXIT_OK


def _cmd_plan(args: argparse.Namespace) -> int:
    from . import outputs
    from .pipeline import CHECK_RATE, plan_scenario, result_of

    scenario = _load(args.scenario, args.quick)
    rate = args.rate if args.rate is not None else scenario.output.sample_rate
    if not (np.isfinite(rate) and 0 < rate <= MAX_RATE_HZ):
        raise BadInputError(f"--rate: must be a rate in (0, {MAX_RATE_HZ:g}] Hz, got {rate}")
    out = _output_dir(args, DEFAULT_OUT / slug(scenario.name))
    console = _console()
    with OutputSet(out) as staged:  # an unwritable folder fails here, before planning
        with console.status(f"planning {scenario.name}"):
            plan = plan_scenario(scenario)
        try:  # 7 columns of float64 per sample, in the sample, the CSV text and the NPZ
            check_allocation(
                f"--rate {rate:g} Hz over {plan.trajectory.duration:.4g} s",
                plan.trajectory.duration * rate + 1,
                400,
                MAX_EXPORT_SAMPLES,
            )
        except InvalidArgumentError as exc:
            raise BadInputError(str(exc)) from None
        smp = plan.sample if rate == CHECK_RATE else plan.trajectory.sample_at_rate(rate)
        files = outputs.write_setpoints(staged.root, scenario, plan.trajectory, rate, smp)
        if not args.no_plots:
            files += outputs.plan_plots(staged.root, scenario, plan)
        if args.animate is not None:
            with console.status(f"animating {scenario.name}"):
                frames = _frames(args.animate)
                files += outputs.plan_animation(staged.root, scenario, plan, frames)
        result = result_of(scenario, plan)
        result.files = [f.name for f in files]
        doc = result.to_dict()
        doc["trajectory"] = outputs.trajectory_metadata(scenario, plan.trajectory, rate)
        dump_json(doc, staged.path("plan.json"))
    _print_summary(console, [result], f"screwplan plan: {scenario.name}")
    console.print(f"wrote {', '.join(result.files)} and plan.json to {out}")
    if plan.violations:
        err("the trajectory breaks limits on the 1 kHz resampling: " + "; ".join(plan.violations))
        return EXIT_FAILED
    return EXIT_OK


def _cmd_track(args: argparse.Namespace) -> int:
    from ..trajectory.export import joint_names
    from . import outputs
    from .pipeline import plan_scenario, result_of, track_scenario
    from .tracklog import write_tracking_npz

    scenario = _load(args.scenario, args.quick)
    out = _output_dir(args, DEFAULT_OUT / slug(scenario.name))
    console = _console()
    with OutputSet(out) as staged:  # an unwritable folder fails here, before planning
        with console.status(f"planning {scenario.name}"):
            plan = plan_scenario(scenario)
        with console.status(f"tracking {scenario.name} in closed loop"):
            try:
                track = track_scenario(scenario, plan)
            except InvalidArgumentError as exc:  # too many ticks for the rate and settle time
                raise BadInputError(f"controller.rate_hz / controller.settle_s: {exc}") from None
        rate = scenario.output.sample_rate
        smp = plan.trajectory.sample_at_rate(rate)
        files = outputs.write_setpoints(staged.root, scenario, plan.trajectory, rate, smp)
        files.append(
            write_tracking_npz(
                staged.path("tracking.npz"),
                track.raw,
                track.log,
                joint_names(plan.trajectory.model),
                robot=scenario.robot.model,
                scenario=scenario.name,
            )
        )
        if not args.no_plots:
            files += outputs.plan_plots(staged.root, scenario, plan)
            files += outputs.track_plots(staged.root, scenario, track)
        if args.animate is not None:
            with console.status(f"animating {scenario.name}"):
                frames = _frames(args.animate)
                files += outputs.track_animation(staged.root, scenario, plan, track, frames)
        result = result_of(scenario, plan, track)
        result.files = [f.name for f in files]
        doc = result.to_dict()
        doc["trajectory"] = outputs.trajectory_metadata(scenario, plan.trajectory, rate)
        doc["controller_statuses"] = dict(track.raw.statuses)
        dump_json(doc, staged.path("track.json"))
    _print_summary(console, [result], f"screwplan track: {scenario.name}")
    for note in result.notes:
        console.print(note)
    console.print(f"wrote {', '.join(result.files)} and track.json to {out}")
    code = EXIT_OK
    if track.violations:
        err("the closed loop broke hard limits: " + "; ".join(track.violations[:10]))
        code = EXIT_FAILED
    tolerance = scenario.controller.tracking_tolerance
    worst = float(np.max(track.position_error)) if len(track.position_error) else 0.0
    if not worst <= tolerance:
        err(
            f"tracking error {1e3 * worst:.3g} mm exceeds [controller] tracking_tolerance_m = "
            f"{tolerance:g} m ({1e3 * tolerance:.3g} mm)"
        )
        code = EXIT_FAILED
    return code


def _cmd_export_c(args: argparse.Namespace) -> int:
    from screwkin.codegen import export_c

    scenario = _load(args.scenario)
    out = _output_dir(args, DEFAULT_OUT / slug(scenario.name) / "c")
    console = _console()
    with console.status(f"generating C for {scenario.name}"):
        exp = export_c(scenario.build_model(), out)
    console.print(
        f"wrote {exp.source.name}, {exp.header.name} and {exp.main.name} to {out} "
        f"(functions {', '.join(exp.functions)}); build the example with "
        f"`cc -O2 -o kin main.c {exp.source.name} -lm`"
    )
    return EXIT_OK


def _cmd_analyze(args: argparse.Namespace) -> int:
    from .pipeline import analyze_scenario

    if args.resolution < 5 or args.resolution > 2001:
        raise BadInputError(
            f"--resolution: expected 5 to 2001 cells per side, got {args.resolution}"
        )
    scenario = _load(args.scenario)
    out = _output_dir(args, DEFAULT_OUT / slug(scenario.name))
    console = _console()
    with console.status(f"mapping the margins of {scenario.name}"):
        analysis = analyze_scenario(scenario, resolution=args.resolution)
    arrays: dict[str, Any] = {}
    for m in analysis.maps:
        arrays.update({f"{m.name}_{m.axes[0]}": m.u, f"{m.name}_{m.axes[1]}": m.v})
        for key in ("reachable", "free", "inverse_margin", "forward_margin", "task"):
            arrays[f"{m.name}_{key}"] = getattr(m, key)
    with OutputSet(out) as staged:
        np.savez(staged.path("analysis.npz"), **arrays)
        files = ["analysis.npz"]
        if not args.no_plots:
            files += _analysis_plots(staged.root, scenario, analysis.maps)
        summary = {
            "scenario": scenario.name,
            "file": str(scenario.path),
            "pose_point": "platform P",
            "tool_offset_m": np.asarray(scenario.robot.tool_offset, dtype=float).tolist(),
            "maps": {m.name: _map_summary(m) for m in analysis.maps},
            "files": files,
        }
        dump_json(summary, staged.path("analysis.json"))
    parts = [
        f"{m.name} reachable {100 * m.reachable_fraction:.1f}%, free {100 * m.free_fraction:.1f}%"
        for m in analysis.maps
    ]
    console.print(
        f"{scenario.name} ({args.resolution}x{args.resolution} grids): {'; '.join(parts)}; "
        f"wrote {', '.join(files)} and analysis.json to {out}"
    )
    return EXIT_OK


_AXIS_LABELS = {
    "tilt_x": "tilt about x (deg)",
    "tilt_y": "tilt about y (deg)",
    "z": "height z of P (m)",
    "x": "x of P (m)",
    "y": "y of P (m)",
}


def _map_summary(m: Any) -> dict[str, Any]:
    """The ``analysis.json`` entry of a map: axes, span, fractions (and areas in m² on x-y)."""
    doc: dict[str, Any] = {
        "axes": list(m.axes),
        "units": list(m.units),
        "fixed": m.fixed,
        "grid": [len(m.u), len(m.v)],
        "margins_vary": m.margins_vary,
        "reachable_fraction": m.reachable_fraction,
        "free_fraction": m.free_fraction,
    }
    if m.units == ("m", "m"):
        doc["reachable_area_m2"] = m.measure(m.reachable)
        doc["free_area_m2"] = m.measure(m.free)
    return doc


def _analysis_plots(out: Path, scenario: Any, maps: Sequence[Any]) -> list[str]:
    """``<map>_margins.png`` per map whose margins vary, ``<map>_reachable.png`` otherwise."""
    from . import plots

    files = []
    for m in maps:
        scale = [np.degrees if unit == "rad" else np.asarray for unit in m.units]
        u, v = scale[0](m.u), scale[1](m.v)
        task = np.column_stack([scale[0](m.task[:, 0]), scale[1](m.task[:, 1])])
        labels: dict[str, Any] = dict(
            xlabel=_AXIS_LABELS[m.axes[0]], ylabel=_AXIS_LABELS[m.axes[1]]
        )
        if m.margins_vary:
            inv = m.inverse_margin[m.reachable]
            flat = inv.size > 0 and float(np.ptp(inv)) <= 1e-12
            note = f"; inverse margin {inv[0]:.3g} everywhere" if flat else ""
            fig = plots.margin_maps(
                u,
                v,
                None if flat else m.inverse_margin,
                m.forward_margin,
                reachable=m.reachable,
                inverse_bound=scenario.margin.inverse,
                forward_bound=scenario.margin.forward,
                task=task,
                title=f"{scenario.name}: margins at {m.fixed}\n"
                f"(free {100 * m.free_fraction:.1f}% of the grid{note})",
                equal_aspect=m.units == ("m", "m"),
                **labels,
            )
            files.append(plots.save(fig, out / f"{m.name}_margins.png").name)
            continue
        fig = plots.workspace_map(
            u,
            v,
            m.reachable.astype(float),
            label="reachable within the travel limits (1) / not (0)",
            title=f"{scenario.name}: reachable at {m.fixed}\n(the margins are the same "
            "everywhere on this slice)",
            path_xy=task,
            **labels,
        )
        files.append(plots.save(fig, out / f"{m.name}_reachable.png").name)
    return files


def _cmd_bench(args: argparse.Namespace) -> int:
    from .scenario import shipped_scenarios

    paths = list(args.scenarios) or shipped_scenarios()
    if not paths:
        raise BadInputError("no scenario files given and none shipped")
    scenarios = [_load(p, args.quick) for p in paths]  # bad input stops before any work
    out = _output_dir(args, DEFAULT_OUT)
    with OutputSet(out) as staged:  # an unwritable folder fails here, before any work
        results = _bench_into(staged, scenarios, args)
    console = _console()
    _print_summary(console, results, "screwplan bench")
    console.print(f"report: {out / 'report.md'}, {out / 'report.json'}")
    for r in results:
        for note in r.notes:
            console.print(f"{r.name}: {note}")
    failed = [r for r in results if not r.ok]
    for r in failed:
        err(f"{r.name} failed: {r.reason}")
    return EXIT_FAILED if failed else EXIT_OK


def _bench_into(
    staged: OutputSet, scenarios: list[Any], args: argparse.Namespace
) -> list[ScenarioResult]:
    """Run the bench, writing every plot and report into the staged set (one folder per
    scenario, named by :func:`unique_slugs` of the scenario names)."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from . import outputs
    from .pipeline import is_failure, plan_scenario, result_of, track_scenario
    from .report import write_json, write_markdown

    root = staged.root
    track = not args.no_track
    results: list[ScenarioResult] = []
    progress = Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TextColumn("{task.completed}/{task.total}"),
        TimeElapsedColumn(),
        console=_console(stderr=True),
        transient=False,
    )
    folders = unique_slugs([s.name for s in scenarios])
    with progress:
        task = progress.add_task("bench", total=len(scenarios))
        for scenario, folder in zip(scenarios, folders, strict=True):
            sub = root / folder
            sub.mkdir(exist_ok=True)
            plan = tr = error = None
            files: list[Path] = []
            try:
                progress.update(task, description=f"{scenario.name}: planning")
                plan = plan_scenario(scenario)
                if not args.no_plots:
                    files += outputs.plan_plots(sub, scenario, plan)
                if track:
                    progress.update(task, description=f"{scenario.name}: tracking")
                    tr = track_scenario(scenario, plan)
                    if not args.no_plots:
                        files += outputs.track_plots(sub, scenario, tr)
            except OSError:
                raise  # the file system, not the scenario: the whole set fails (exit 2)
            except Exception as exc:  # recorded; one broken scenario must not lose the run
                if not is_failure(exc):
                    progress.console.print(
                        f"[red]{scenario.name}: unexpected {type(exc).__name__} (a bug?); "
                        "recorded as failed"
                    )
                error = exc
            result = result_of(scenario, plan, tr, error)
            result.files = [f.relative_to(root).as_posix() for f in files]
            results.append(result)
            progress.advance(task)
        progress.update(task, description="bench")
    extra = {"quick": bool(args.quick), "tracking": track}
    write_json(results, root / "report.json", extra={"options": extra})
    options = {"Options": f"quick={args.quick}, tracking={'on' if track else 'off'}"}
    write_markdown(results, root / "report.md", extra=options)
    if not args.no_plots:
        from . import plots

        fig = plots.bench_summary(
            [r.name for r in results],
            [r.speed_ratio for r in results],
            [r.acceleration_ratio for r in results],
            [r.duration_s for r in results],
        )
        plots.save(fig, root / "summary.png")
    return results


def _print_summary(console: Any, results: list[ScenarioResult], title: str) -> None:
    from .report import summary_table

    console.print(summary_table(results, title=title))


def exit_process(code: int) -> NoReturn:
    """End the process with ``code``: Ctrl-C is ignored from here on (the outputs are complete;
    an interrupt during the interpreter's teardown would only print "Exception ignored in ...
    KeyboardInterrupt" from a weakref callback), and an interrupted run (130) skips the
    interpreter's finalisation.

    After a Ctrl-C the command has already rolled back or committed its outputs, but a native
    library interrupted mid-call may still hold state whose teardown at interpreter exit calls
    into Python without the GIL ("Fatal Python error: PyThreadState_Get ... finalizing", exit
    -6 instead of 130: seen in 1 of 40 interrupts of ``plan``). So the streams are flushed and the
    process ends at once with ``os._exit``.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if code == 130:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    sys.exit(code)


if __name__ == "__main__":  # pragma: no cover
    exit_process(main())
