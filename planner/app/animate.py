"""Animations of a trajectory or a closed-loop run: the robot moving, margins as colour.

Each frame shows the 3-D drawing of :func:`planner.app.draw.draw_robot` at one time (limbs
coloured by their inverse margin, the platform by the forward margin), the top view of the feet
with their paths (:func:`planner.app.draw.draw_top_view`) and the margins against time with a
cursor. GIF files are written with Pillow (a matplotlib dependency); MP4 files need ``ffmpeg``
on the ``PATH``.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from screwkin import Pose

from ..errors import InvalidArgumentError
from ..limits import MotorLimits, SingularityMargin
from .draw import draw_robot, draw_top_view

__all__ = ["Animation", "animate", "ffmpeg_available", "frame_indices"]


@dataclass(frozen=True)
class Animation:
    """A written animation: its ``path``, the number of ``frames`` and the sample ``indices``
    shown (into the times given)."""

    path: Path
    frames: int
    indices: np.ndarray


def ffmpeg_available() -> bool:
    """True when ``ffmpeg`` is on the ``PATH`` (MP4 output)."""
    return shutil.which("ffmpeg") is not None


def frame_indices(times: np.ndarray, max_frames: int) -> np.ndarray:
    """At most ``max_frames`` sample indices evenly spread in time, first and last included."""
    times = np.asarray(times, dtype=float)
    n = min(int(max_frames), len(times))
    if n < 2:
        return np.zeros(1, dtype=int)
    wanted = np.linspace(times[0], times[-1], n)
    idx = np.searchsorted(times, wanted).clip(0, len(times) - 1)
    idx[-1] = len(times) - 1
    return np.unique(idx)


def animate(
    path: str | Path,
    model: Any,
    times: np.ndarray,
    poses: Pose,
    *,
    limits: MotorLimits | None = None,
    margin: SingularityMargin | None = None,
    inverse_margins: np.ndarray | None = None,
    forward_margin: np.ndarray | None = None,
    reference: Pose | None = None,
    max_frames: int = 90,
    fps: float = 15.0,
    dpi: int = 80,
    title: str = "",
) -> Animation:
    """Write the animation of ``poses`` (a batch, at ``times`` s) to ``path`` (``.gif``/``.mp4``).

    Parameters
    ----------
    inverse_margins, forward_margin
        ``(N, n_limbs)`` and ``(N,)`` margins to colour by and plot (default: the model's).
    reference
        The poses the motion should follow (a tracking run's plan), drawn dashed in the top
        view.
    max_frames, fps, dpi
        At most this many frames (evenly spread in time), shown at ``fps`` frames per second.

    Raises
    ------
    InvalidArgumentError
        On another suffix than ``.gif``/``.mp4``, an MP4 without ``ffmpeg``, or mismatched
        lengths.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise InvalidArgumentError("path", f"{path.name}: write a .gif (or .mp4 with ffmpeg)")
    if suffix == ".mp4" and not ffmpeg_available():
        raise InvalidArgumentError("path", f"{path.name}: ffmpeg is not on PATH; write a .gif")
    times = np.asarray(times, dtype=float)
    if poses.batch_shape != (len(times),):
        raise InvalidArgumentError(
            "poses", f"expected {len(times)} poses for {len(times)} times, got {poses.batch_shape}"
        )
    if inverse_margins is None:
        inverse_margins = model.inverse_margins(poses)
    if forward_margin is None:
        forward_margin = model.forward_margin(poses)
    inv = np.asarray(inverse_margins, dtype=float).reshape(len(times), -1)
    fwd = np.asarray(forward_margin, dtype=float).reshape(len(times))
    idx = frame_indices(times, max_frames)

    fig = Figure(figsize=(11.0, 6.0), dpi=dpi)  # a fixed layout: a layout engine is slow here
    FigureCanvasAgg(fig)
    grid = fig.add_gridspec(
        2, 2, width_ratios=(1.35, 1.0), height_ratios=(1.6, 1.0),
        left=0.02, right=0.97, top=0.9, bottom=0.09, wspace=0.2, hspace=0.35,
    )  # fmt: skip
    ax3 = fig.add_subplot(grid[:, 0], projection="3d")
    ax_top = fig.add_subplot(grid[0, 1])
    ax_m = fig.add_subplot(grid[1, 1])
    for i in range(inv.shape[1]):
        ax_m.plot(times, inv[:, i], lw=1.0, label=f"inverse {i + 1}")
    ax_m.plot(times, fwd, "k", lw=1.4, label="forward")
    if margin is not None:
        ax_m.axhline(margin.inverse, color="r", ls="--", lw=0.8)
        ax_m.axhline(margin.forward, color="k", ls="--", lw=0.8)
    ax_m.set_xlabel("time (s)")
    ax_m.set_ylabel("margin")
    ax_m.grid(alpha=0.3)
    ax_m.legend(fontsize="x-small", ncol=3, loc="lower left")
    cursor = ax_m.axvline(times[0], color="0.3", lw=1.0)

    def update(frame: int) -> None:
        k = int(idx[frame])
        pose = poses[k]
        ax3.cla()
        ax_top.cla()
        draw_robot(
            ax3,
            model,
            pose,
            limits=limits,
            margin=margin,
            inverse_margins=inv[k],
            forward_margin=float(fwd[k]),
        )
        draw_top_view(ax_top, model, pose, limits=limits, margin=margin, path=poses)
        if reference is not None:
            rp = np.asarray(reference.position)
            ax_top.plot(rp[:, 0], rp[:, 1], "k--", lw=0.8)
        ax3.set_title(
            f"t = {times[k]:.3f} s   min inverse {inv[k].min():.3f}   forward {fwd[k]:.3f}",
            fontsize=9,
        )
        cursor.set_xdata([times[k], times[k]])

    if title:
        fig.suptitle(title)
    _write(path, fig, update, len(idx), fps)
    return Animation(path, len(idx), idx)


def _write(path: Path, fig: Any, update: Any, frames: int, fps: float) -> None:
    """Draw each frame once and write it: Pillow for a GIF, ffmpeg for an MP4."""
    if path.suffix.lower() == ".mp4":
        from matplotlib.animation import FFMpegWriter

        writer = FFMpegWriter(fps=round(fps))
        with writer.saving(fig, str(path), fig.dpi):
            for k in range(frames):
                update(k)
                writer.grab_frame()
        return
    from PIL import Image

    images = []
    for k in range(frames):
        update(k)
        fig.canvas.draw()
        rgba = np.asarray(fig.canvas.buffer_rgba())
        images.append(
            Image.fromarray(rgba[..., :3].copy()).quantize(colors=255, dither=Image.Dither.NONE)
        )
    images[0].save(
        path,
        save_all=True,
        append_images=images[1:],
        duration=round(1000 / fps),
        loop=0,
        disposal=2,
    )
