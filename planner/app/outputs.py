"""The files ``screwplan plan`` and ``track`` write: setpoints, plots, drawings, animations.

Setpoints (:func:`write_setpoints`): ``trajectory.csv``, ``trajectory.npz`` (with units, joint
names, robot and scenario), ``joint_trajectory.yaml`` and ``joint_trajectory.json``
(``trajectory_msgs/JointTrajectory``-shaped). Plots (:func:`plan_plots`, :func:`track_plots`):
motor profiles labelled by the model's motor names, margins, the platform path, the tracking
errors, and ``robot.png``, the robot drawn at the start pose with the top view of the feet and
their paths. Animations (:func:`plan_animation`, :func:`track_animation`): ``animation.gif``
(plan) or ``tracking.gif`` (the closed-loop run), plus ``.mp4`` when ffmpeg is present.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from screwkin import Pose

__all__ = [
    "plan_animation",
    "plan_plots",
    "track_animation",
    "track_plots",
    "trajectory_metadata",
    "write_setpoints",
]

#: Default frames of the animations written by ``--animate`` (evenly spread in time).
ANIMATION_FRAMES = 48


def trajectory_metadata(scenario: Any, trajectory: Any, rate: float) -> dict[str, Any]:
    """The ``trajectory`` block of ``plan.json``/``track.json``: joint names, units, robot,
    scenario, the setpoint rate and which point the poses are of (``pose_point``: the
    platform's reference point P, ``tool_offset_m`` from the scenario's task point)."""
    from ..trajectory.export import units

    names = list(trajectory.joint_names)
    return {
        "joint_names": names,
        "units": units(names),
        "robot": scenario.robot.model,
        "scenario": scenario.name,
        "rate_hz": rate,
        "pose_point": "platform P (task poses are of the tool point P + R tool_offset_m)",
        "tool_offset_m": np.asarray(scenario.robot.tool_offset, dtype=float).tolist(),
    }


def write_setpoints(out: Path, scenario: Any, trajectory: Any, rate: float, sample: Any) -> list:
    """Write the four setpoint files of ``sample`` (``trajectory.sample_at_rate(rate)``)."""
    trajectory.to_csv(out / "trajectory.csv", rate, sample=sample)
    trajectory.to_npz(
        out / "trajectory.npz",
        rate,
        sample=sample,
        robot=scenario.robot.model,
        scenario=scenario.name,
    )
    trajectory.to_joint_trajectory(out / "joint_trajectory.yaml", rate, sample=sample)
    trajectory.to_joint_trajectory(out / "joint_trajectory.json", rate, sample=sample)
    names = ("trajectory.csv", "trajectory.npz", "joint_trajectory.yaml", "joint_trajectory.json")
    return [out / n for n in names]


def _force_panel(scenario: Any, plan: Any) -> dict[str, Any]:
    """The motor forces of the plan's sample and their limit for the motor-profile figure,
    when the scenario has a ``[payload]`` (else no panel)."""
    if scenario.payload is None:
        return {}
    model = plan.trajectory.model
    forces = scenario.payload.on_sample(model, plan.sample)
    return {"forces": forces, "force_limit": scenario.limits.force}


def plan_plots(out: Path, scenario: Any, plan: Any, prefix: str = "") -> list[Path]:
    """Motor profiles, margins, the platform path and the robot drawing of a plan."""
    from . import plots
    from .draw import robot_figure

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
                labels=plan.trajectory.joint_names,
                title=title,
                **_force_panel(scenario, plan),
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
    model = plan.trajectory.model
    fig = robot_figure(
        model,
        smp.poses[0],
        limits=lim,
        margin=scenario.margin,
        path=smp.poses[:: max(1, len(smp.times) // 200)],
        title=f"{scenario.name}: the robot at the start, paths of the motion",
    )
    files.append(plots.save(fig, out / f"{prefix}robot.png"))
    return files


def track_plots(out: Path, scenario: Any, track: Any, prefix: str = "") -> list[Path]:
    """The tracking errors and tick-time histogram of a closed-loop run."""
    from . import plots

    fig = plots.tracking(
        track.times,
        track.position_error,
        track.orientation_error,
        track.tick_times,
        title=f"{scenario.name}: closed-loop tracking",
    )
    return [plots.save(fig, out / f"{prefix}tracking.png")]


def _animations(out: Path, stem: str, **kw: Any) -> list[Path]:
    from .animate import animate, ffmpeg_available

    files = [animate(out / f"{stem}.gif", **kw).path]
    if ffmpeg_available():
        files.append(animate(out / f"{stem}.mp4", **kw).path)
    return files


def plan_animation(
    out: Path, scenario: Any, plan: Any, frames: int = ANIMATION_FRAMES
) -> list[Path]:
    """``animation.gif`` (and ``.mp4`` with ffmpeg) of the planned motion."""
    smp = plan.sample
    return _animations(
        out,
        "animation",
        model=plan.trajectory.model,
        times=smp.times,
        poses=smp.poses,
        limits=scenario.limits,
        margin=scenario.margin,
        inverse_margins=smp.inverse_margins,
        forward_margin=smp.forward_margin,
        max_frames=frames,
        title=f"{scenario.name}: planned motion",
    )


def track_animation(
    out: Path, scenario: Any, plan: Any, track: Any, frames: int = ANIMATION_FRAMES
) -> list[Path]:
    """``tracking.gif`` (and ``.mp4`` with ffmpeg) of the closed-loop run, the plan dashed."""
    raw = track.raw
    margins = np.asarray(raw.margins, dtype=float)
    T = float(plan.trajectory.duration)
    reference = plan.trajectory.pose_at(np.minimum(np.asarray(raw.times), T))
    return _animations(
        out,
        "tracking",
        model=plan.trajectory.model,
        times=np.asarray(raw.times),
        poses=Pose(np.asarray(raw.positions), np.asarray(raw.rotations)),
        limits=scenario.limits,
        margin=scenario.margin,
        inverse_margins=margins[:, :-1],
        forward_margin=margins[:, -1],
        reference=reference,
        max_frames=frames,
        title=f"{scenario.name}: closed-loop run",
    )
