"""The ``screwplan`` command.

::

    screwplan bench [SCENARIO ...] [-o DIR]   plan, time and track scenarios (all shipped ones by
                                              default); summary table, Markdown/JSON report, plots
    screwplan plan SCENARIO [-o DIR]          the trajectory as CSV and NPZ, with plots
    screwplan track SCENARIO [-o DIR]         plan, then the closed-loop simulation, with plots
    screwplan analyze SCENARIO [-o DIR]       singularity and workspace maps of the robot
    screwplan list                            the shipped scenarios
    screwplan sweep SWEEP [-o DIR]            a design sweep on Dask (planner.app.sweep_cli)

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
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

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
from .report import ScenarioResult, dump_json

__all__ = ["EXIT_FAILED", "EXIT_OK", "EXIT_USAGE", "build_parser", "main"]

DEFAULT_OUT = Path("screwplan-out")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``screwplan``."""
    parser = argparse.ArgumentParser(
        prog="screwplan",
        description=(
            "Plan, time, track and analyse motions of parallel manipulators from scenario files "
            "(reciprocal-screw kinematics, CasADi/IPOPT trajectory optimisation, QP "
            "resolved-rate control)."
        ),
        epilog="Exit codes: 0 done, 1 planning or tracking failed, 2 bad input.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    def common(p: argparse.ArgumentParser, out_help: str) -> None:
        p.add_argument("-o", "--output", type=Path, default=None, metavar="DIR", help=out_help)
        p.add_argument(
            "--quick",
            action="store_true",
            help="fewer knots and path samples (smoke tests; figures are less accurate)",
        )
        p.add_argument("--no-plots", action="store_true", help="do not write PNG plots")

    p = sub.add_parser(
        "bench",
        help="plan, time and track scenarios; summary table, report and plots",
        description="Run every given scenario (default: all shipped ones) through the planner "
        "and the closed-loop controller; print a summary table and write report.md, "
        "report.json and plots to the output folder.",
    )
    p.add_argument("scenarios", nargs="*", type=Path, metavar="SCENARIO", help="scenario files")
    common(p, f"output folder (default ./{DEFAULT_OUT}/)")
    p.add_argument("--no-track", action="store_true", help="skip the closed-loop simulation")
    p.set_defaults(func=_cmd_bench)

    p = sub.add_parser("plan", help="plan one scenario; CSV/NPZ setpoints and plots")
    p.add_argument("scenario", type=Path, metavar="SCENARIO")
    common(p, f"output folder (default ./{DEFAULT_OUT}/<name>/)")
    p.add_argument(
        "--rate", type=float, default=None, metavar="HZ", help="setpoint rate of the CSV/NPZ"
    )
    p.set_defaults(func=_cmd_plan)

    p = sub.add_parser("track", help="plan one scenario, then simulate the closed loop")
    p.add_argument("scenario", type=Path, metavar="SCENARIO")
    common(p, f"output folder (default ./{DEFAULT_OUT}/<name>/)")
    p.set_defaults(func=_cmd_track)

    p = sub.add_parser("analyze", help="singularity and workspace maps of a scenario's robot")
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
        return args.func(args)
    except (ScenarioError, BadInputError) as exc:
        err(f"bad input: {exc}")
        return EXIT_USAGE
    except KeyboardInterrupt:
        err("interrupted; the previous outputs are unchanged")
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


def _load(path: Path, quick: bool = False) -> Any:
    from .scenario import load_scenario

    scenario = load_scenario(path)
    return scenario.quick() if quick else scenario


def _plan_plots(out: Path, scenario: Any, plan: Any, prefix: str = "") -> list[Path]:
    from . import plots

    smp = plan.sample
    lim = scenario.limits
    title = f"{scenario.name}: duration {plan.trajectory.duration:.3f} s"
    files = [
        plots.save(
            plots.motor_profiles(
                smp.times,
                smp.q,
                smp.qdot,
                smp.qddot,
                velocity_limit=lim.velocity,
                acceleration_limit=lim.acceleration,
                lower=lim.lower,
                upper=lim.upper,
                title=title,
            ),
            out / f"{prefix}motors.png",
        ),
        plots.save(
            plots.margins(
                smp.times,
                smp.inverse_margins,
                smp.forward_margin,
                inverse_bound=scenario.margin.inverse,
                forward_bound=scenario.margin.forward,
                title=f"{scenario.name}: singularity margins",
            ),
            out / f"{prefix}margins.png",
        ),
    ]
    waypoints = np.array([w.position for w in scenario.task.waypoints]).reshape(-1, 3)
    files.append(
        plots.save(
            plots.platform_path(
                smp.poses.position, waypoints=waypoints, title=f"{scenario.name}: platform path"
            ),
            out / f"{prefix}path.png",
        )
    )
    return files


def _track_plots(out: Path, scenario: Any, track: Any, prefix: str = "") -> list[Path]:
    from . import plots

    fig = plots.tracking(
        track.times,
        track.position_error,
        track.orientation_error,
        track.tick_times,
        title=f"{scenario.name}: closed-loop tracking",
    )
    return [plots.save(fig, out / f"{prefix}tracking.png")]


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
        plan.trajectory.to_csv(staged.path("trajectory.csv"), rate, sample=smp)
        plan.trajectory.to_npz(staged.path("trajectory.npz"), rate, sample=smp)
        files = [staged.path("trajectory.csv"), staged.path("trajectory.npz")]
        if not args.no_plots:
            files += _plan_plots(staged.root, scenario, plan)
        result = result_of(scenario, plan)
        result.files = [f.name for f in files]
        dump_json(result.to_dict(), staged.path("plan.json"))
    _print_summary(console, [result], f"screwplan plan: {scenario.name}")
    console.print(f"wrote {', '.join(result.files)} and plan.json to {out}")
    if plan.violations:
        err("the trajectory breaks limits on the 1 kHz resampling: " + "; ".join(plan.violations))
        return EXIT_FAILED
    return EXIT_OK


def _cmd_track(args: argparse.Namespace) -> int:
    from .pipeline import plan_scenario, result_of, track_scenario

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
        np.savez(
            staged.path("tracking.npz"),
            times=track.times,
            q=track.q,
            position_error=track.position_error,
            orientation_error=track.orientation_error,
            tick_times=track.tick_times,
        )
        files = [staged.path("tracking.npz")]
        if not args.no_plots:
            files += _plan_plots(staged.root, scenario, plan)
            files += _track_plots(staged.root, scenario, track)
        result = result_of(scenario, plan, track)
        result.files = [f.name for f in files]
        dump_json(result.to_dict(), staged.path("track.json"))
    _print_summary(console, [result], f"screwplan track: {scenario.name}")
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


def _cmd_analyze(args: argparse.Namespace) -> int:
    if args.resolution < 5 or args.resolution > 2001:
        raise BadInputError(
            f"--resolution: expected 5 to 2001 cells per side, got {args.resolution}"
        )
    scenario = _load(args.scenario)
    out = _output_dir(args, DEFAULT_OUT / slug(scenario.name))
    console = _console()
    with OutputSet(out) as staged:
        _, files, a = _analyze_into(staged, console, scenario, args)
    console.print(
        f"{scenario.name}: reachable {100 * a.reachable.mean():.1f}% "
        f"({1e4 * a.reachable_area:.4g} cm²), singularity-free {100 * a.free_fraction:.1f}% "
        f"({1e4 * a.free_area:.4g} cm²) of the {len(a.x)}x{len(a.y)} slice; wrote "
        f"{', '.join(files)} and analysis.json to {out}"
    )
    return EXIT_OK


def _analyze_into(
    staged: OutputSet, console: Any, scenario: Any, args: argparse.Namespace
) -> tuple[dict[str, Any], list[str], Any]:
    from .pipeline import analyze_scenario, singularity_map

    out = staged.root
    with console.status(f"mapping the workspace of {scenario.name}"):
        a = analyze_scenario(scenario, resolution=args.resolution)
        smap = singularity_map(scenario, resolution=args.resolution)
    np.savez(
        out / "analysis.npz",
        x=a.x,
        y=a.y,
        reachable=a.reachable,
        free=a.free,
        inverse_margin=a.inverse_margin,
        forward_margin=a.forward_margin,
        map_tilt=smap.tilt,
        map_height=smap.height,
        map_reachable=smap.reachable,
        map_inverse_margin=smap.inverse_margin,
        map_forward_margin=smap.forward_margin,
    )
    files = ["analysis.npz"]
    if not args.no_plots:
        from . import plots

        slice_text = f"z = {a.height:.3f} m, rotvec = {np.degrees(a.rotvec).round(1)} deg"
        for key, values, bound in (
            ("inverse", a.inverse_margin, scenario.margin.inverse),
            ("forward", a.forward_margin, scenario.margin.forward),
        ):
            fig = plots.workspace_map(
                a.x,
                a.y,
                values,
                reachable=a.reachable,
                bound=bound,
                label=f"{key} margin",
                title=f"{scenario.name}: {key} margin, {slice_text}",
            )
            files.append(plots.save(fig, out / f"{key}_margin_map.png").name)
        fig = plots.workspace_map(
            a.x,
            a.y,
            a.free.astype(float),
            reachable=a.reachable,
            label="singularity-free (1) / too close (0)",
            title=f"{scenario.name}: free workspace {100 * a.free_fraction:.1f}% of the slice",
        )
        files.append(plots.save(fig, out / "free_workspace_map.png").name)
        for key, values, bound in (
            ("inverse", smap.inverse_margin, scenario.margin.inverse),
            ("forward", smap.forward_margin, scenario.margin.forward),
        ):
            fig = plots.workspace_map(
                np.degrees(smap.tilt),
                smap.height,
                values,
                reachable=smap.reachable,
                bound=bound,
                label=f"{key} margin",
                title=f"{scenario.name}: {key} margin over height and tilt about x",
                xlabel="tilt about x (deg)",
                ylabel="height z (m)",
                equal_aspect=False,
            )
            files.append(plots.save(fig, out / f"{key}_margin_height_tilt.png").name)
    summary = {
        "scenario": scenario.name,
        "file": str(scenario.path),
        "slice_height_m": a.height,
        "slice_rotvec_rad": a.rotvec,
        "grid": [len(a.x), len(a.y)],
        "reachable_fraction": float(a.reachable.mean()),
        "free_fraction": a.free_fraction,
        "reachable_area_m2": a.reachable_area,
        "free_area_m2": a.free_area,
        "files": files,
    }
    dump_json(summary, out / "analysis.json")
    return summary, files, a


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
                    files += _plan_plots(sub, scenario, plan)
                if track:
                    progress.update(task, description=f"{scenario.name}: tracking")
                    tr = track_scenario(scenario, plan)
                    if not args.no_plots:
                        files += _track_plots(sub, scenario, tr)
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
    notes = {"Options": f"quick={args.quick}, tracking={'on' if track else 'off'}"}
    write_markdown(results, root / "report.md", extra=notes)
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


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
