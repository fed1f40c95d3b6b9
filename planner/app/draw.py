"""Drawings of the robots: a 3-D view at a pose and a top view of the feet, margins as colour.

:func:`robot_geometry` reads the points to draw from a model at a pose (the limb bases -- the
feet of the Tsai-Tahmasebi robot, the base joints of the others --, the platform joints, the
joint axes); :func:`draw_robot` draws them in 3-D with the base, the motor travel regions, the
limbs coloured by their inverse margin, the platform coloured by the forward margin and the
platform frame ``(u, v, w)`` (red, green, blue); :func:`draw_top_view` draws the base plane from
above with the travel regions, the foot regions and, for a motion, the paths of the feet.

The colour scale is :data:`MARGIN_CMAP` over ``[0, 1]`` (red at a singularity, green far from
one); a margin below its bound is drawn with a thicker, dashed line. Figures are built on the
Agg canvas (:func:`planner.app.plots.figure`): nothing here needs a display or pyplot.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from screwkin import Pose
from screwkin.manipulators.gough_stewart.model import GoughStewart
from screwkin.manipulators.three_rps.model import ThreeRPS
from screwkin.manipulators.tsai_tahmasebi.model import TsaiTahmasebi

from ..errors import InvalidArgumentError
from ..limits import FootDisk, FootPolygon, MotorLimits, SingularityMargin
from .plots import figure

__all__ = [
    "MARGIN_CMAP",
    "RobotGeometry",
    "draw_robot",
    "draw_top_view",
    "margin_colour",
    "robot_figure",
    "robot_geometry",
]

#: Colour map of the margins (0 = singular).
MARGIN_CMAP = "RdYlGn"


@dataclass(frozen=True)
class RobotGeometry:
    """The points of a robot at one pose, base frame, metres.

    Attributes
    ----------
    limb_bases
        ``(n_limbs, 3)`` lower ends of the limbs (feet ``A_i`` or base joints).
    limb_tops
        ``(n_limbs, 3)`` platform joints ``B_i``.
    base_outline
        ``(k, 3)`` closed polygon of the base drawn under the robot.
    platform_outline
        ``(m, 3)`` polygon of the platform (its joints in angular order).
    base_axes, top_axes
        ``(n_limbs, 3)`` unit revolute axes at the limb bases or tops, or ``None`` (no revolute
        joint there).
    base_joint, top_joint
        The joint kinds, for the legend (``"spherical"``, ``"universal"``, ``"revolute"``).
    planar_feet
        True when the limb bases are feet moved by ``(x, y)`` motor pairs on the base plane.
    size
        A length to scale frames and axes by (the platform radius).
    """

    limb_bases: np.ndarray
    limb_tops: np.ndarray
    base_outline: np.ndarray
    platform_outline: np.ndarray
    base_axes: np.ndarray | None
    top_axes: np.ndarray | None
    base_joint: str
    top_joint: str
    planar_feet: bool
    size: float


def _angular_order(points: np.ndarray) -> np.ndarray:
    c = points[:, :2] - points[:, :2].mean(axis=0)
    return np.argsort(np.arctan2(c[:, 1], c[:, 0]))


def _tt(model: TsaiTahmasebi, pose: Pose) -> RobotGeometry:
    g = model.limb_geometry(pose)
    size = float(np.max(np.linalg.norm(model.platform_points, axis=1)))
    order = _angular_order(model.platform_points)
    A = np.asarray(g.A)
    lo, hi = A[:, :2].min(axis=0) - 0.3 * size, A[:, :2].max(axis=0) + 0.3 * size
    square = np.array([[lo[0], lo[1], 0], [hi[0], lo[1], 0], [hi[0], hi[1], 0], [lo[0], hi[1], 0]])
    return RobotGeometry(
        limb_bases=A,
        limb_tops=np.asarray(g.B),
        base_outline=square,
        platform_outline=np.asarray(g.B)[order],
        base_axes=None,
        top_axes=np.asarray(g.s6),
        base_joint="spherical",
        top_joint="revolute",
        planar_feet=True,
        size=size,
    )


def _legs(model: GoughStewart | ThreeRPS, pose: Pose, axes: np.ndarray | None) -> RobotGeometry:
    base = np.asarray(model.base_points)
    tops = np.asarray(pose.apply(np.asarray(model.platform_points)))
    size = float(np.max(np.linalg.norm(model.platform_points, axis=1)))
    return RobotGeometry(
        limb_bases=base,
        limb_tops=tops,
        base_outline=base[_angular_order(base)],
        platform_outline=tops[_angular_order(np.asarray(model.platform_points))],
        base_axes=axes,
        top_axes=None,
        base_joint="universal" if axes is None else "revolute",
        top_joint="spherical",
        planar_feet=False,
        size=size,
    )


_GEOMETRY: dict[type, Callable[[Any, Pose], RobotGeometry]] = {
    TsaiTahmasebi: _tt,
    GoughStewart: lambda m, p: _legs(m, p, None),
    ThreeRPS: lambda m, p: _legs(m, p, np.asarray(m.base_axes)),
}


def robot_geometry(model: Any, pose: Pose) -> RobotGeometry:
    """The points to draw of ``model`` at one numeric ``pose``.

    Raises
    ------
    InvalidArgumentError
        For a model this module cannot draw (not one of the shipped robots) or a batch pose.
    screwkin.errors.UnreachablePoseError
        When a Tsai-Tahmasebi limb cannot reach the pose.
    """
    if not isinstance(pose, Pose) or pose.is_symbolic or pose.batch_shape != ():
        raise InvalidArgumentError("pose", "expected one numeric Pose")
    for kind, build in _GEOMETRY.items():
        if isinstance(model, kind):
            return build(model, pose)
    names = ", ".join(k.__name__ for k in _GEOMETRY)
    raise InvalidArgumentError(
        "model", f"cannot draw a {type(model).__name__}; drawable models: {names}"
    )


def margin_colour(value: float, cmap: str = MARGIN_CMAP) -> tuple[float, float, float, float]:
    """The RGBA colour of a margin ``value`` in ``[0, 1]``."""
    from matplotlib import colormaps

    return colormaps[cmap](float(np.clip(value, 0.0, 1.0)))


def _bounds(limits: MotorLimits | None, n: int) -> tuple[np.ndarray, np.ndarray]:
    if limits is None:
        return np.full(n, -np.inf), np.full(n, np.inf)
    lo = np.broadcast_to(np.asarray(limits.lower, dtype=float), (n,))
    hi = np.broadcast_to(np.asarray(limits.upper, dtype=float), (n,))
    return lo, hi


def _region_outline(region: FootDisk | FootPolygon) -> np.ndarray:
    if isinstance(region, FootDisk):
        a = np.linspace(0, 2 * np.pi, 73)
        return np.stack(
            [
                region.center[0] + region.radius * np.cos(a),
                region.center[1] + region.radius * np.sin(a),
            ],
            axis=1,
        )
    v = np.asarray(region.vertices, dtype=float)
    return np.vstack([v, v[:1]])


def _travel_boxes(limits: MotorLimits | None, n_feet: int) -> list[np.ndarray | None]:
    """Per foot the closed rectangle of its x and y travel (``None`` when unbounded)."""
    lo, hi = _bounds(limits, 2 * n_feet)
    boxes: list[np.ndarray | None] = []
    for i in range(n_feet):
        x0, x1, y0, y1 = lo[2 * i], hi[2 * i], lo[2 * i + 1], hi[2 * i + 1]
        if not np.all(np.isfinite([x0, x1, y0, y1])):
            boxes.append(None)
            continue
        boxes.append(np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]]))
    return boxes


def _limb_style(value: float, bound: float | None) -> dict[str, Any]:
    below = bound is not None and value < bound
    return {
        "color": margin_colour(value),
        "lw": 4.0 if below else 3.0,
        "ls": "--" if below else "-",
    }


def draw_robot(
    ax: Any,
    model: Any,
    pose: Pose,
    *,
    limits: MotorLimits | None = None,
    margin: SingularityMargin | None = None,
    inverse_margins: np.ndarray | None = None,
    forward_margin: float | None = None,
    frame: bool = True,
) -> RobotGeometry:
    """Draw ``model`` at ``pose`` on the 3-D axes ``ax``; return what was drawn.

    Parameters
    ----------
    limits
        Motor limits: the travel rectangles of the feet (and their foot regions) on the base
        plane, or the stroke of each leg (a thick translucent segment along the leg from
        ``lower`` to ``upper`` length).
    margin
        Bounds: a limb (platform) whose inverse (forward) margin is below its bound is dashed.
    inverse_margins, forward_margin
        The margins to colour by; default the model's at ``pose``.
    frame
        Draw the platform frame ``(u, v, w)`` and the base frame.
    """
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    g = robot_geometry(model, pose)
    inv = np.asarray(
        model.inverse_margins(pose) if inverse_margins is None else inverse_margins, dtype=float
    ).reshape(-1)
    fwd = float(model.forward_margin(pose) if forward_margin is None else forward_margin)
    s = g.size
    base = np.vstack([g.base_outline, g.base_outline[:1]])
    ax.add_collection3d(
        Poly3DCollection([g.base_outline], facecolor=(0.6, 0.6, 0.6, 0.15), edgecolor="0.5")
    )
    ax.plot(base[:, 0], base[:, 1], base[:, 2], color="0.5", lw=0.8)
    n = len(g.limb_bases)
    view = np.vstack([g.limb_bases, g.limb_tops, [pose.position]])
    view_lo, view_hi = view.min(axis=0) - 0.4 * s, view.max(axis=0) + 0.4 * s
    if g.planar_feet:
        # the 3-D axes do not clip: keep the base-plane outlines inside the view
        for i, box in enumerate(_travel_boxes(limits, n)):
            if box is not None:
                xy = np.clip(box, view_lo[:2], view_hi[:2])
                ax.plot(xy[:, 0], xy[:, 1], 0 * xy[:, 0], color=f"C{i}", lw=0.8, alpha=0.7)
        for i, region in enumerate(() if limits is None else (limits.foot_regions or ())):
            xy = _region_outline(region)
            inside = np.all((xy >= view_lo[:2]) & (xy <= view_hi[:2]), axis=1)
            xy = np.where(inside[:, None], xy, np.nan)
            ax.plot(xy[:, 0], xy[:, 1], 0 * xy[:, 0], color=f"C{i}", lw=1.2, ls=":")
    else:
        lo, hi = _bounds(limits, n)
        for i in range(n):
            if not (np.isfinite(lo[i]) and np.isfinite(hi[i])):
                continue
            d = g.limb_tops[i] - g.limb_bases[i]
            d = d / np.linalg.norm(d)
            seg = g.limb_bases[i] + np.outer([max(lo[i], 0.0), hi[i]], d)
            ax.plot(seg[:, 0], seg[:, 1], seg[:, 2], color=f"C{i}", lw=9, alpha=0.18)
    bound_inv = None if margin is None else margin.inverse
    for i in range(n):
        a, b = g.limb_bases[i], g.limb_tops[i]
        ax.plot(*np.stack([a, b], axis=1), **_limb_style(inv[min(i, len(inv) - 1)], bound_inv))
    A, B = g.limb_bases, g.limb_tops
    ax.scatter(A[:, 0], A[:, 1], A[:, 2], color="k", s=28, depthshade=False)
    ax.scatter(B[:, 0], B[:, 1], B[:, 2], color="k", s=18, marker="s", depthshade=False)
    for pts, axes in ((A, g.base_axes), (B, g.top_axes)):
        if axes is None:
            continue
        for p, e in zip(pts, axes, strict=True):
            seg = p + np.outer([-0.3 * s, 0.3 * s], e)
            ax.plot(seg[:, 0], seg[:, 1], seg[:, 2], color="k", lw=2.2)
    below = margin is not None and fwd < margin.forward
    ax.add_collection3d(
        Poly3DCollection(
            [g.platform_outline],
            facecolor=(*margin_colour(fwd)[:3], 0.55),
            edgecolor="k",
            linewidths=2.0 if below else 1.0,
            linestyles="--" if below else "-",
        )
    )
    if frame:
        R, p = np.asarray(pose.rotation), np.asarray(pose.position)
        for k, c in enumerate("rgb"):
            ax.quiver(*p, *(0.8 * s * R[:, k]), color=c, lw=1.6, arrow_length_ratio=0.2)
            ax.quiver(0, 0, 0, *(0.6 * s * np.eye(3)[k]), color=c, lw=0.8, alpha=0.6)
    _equal_3d(ax, view, 0.4 * s)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    return g


def _equal_3d(ax: Any, points: np.ndarray, pad: float) -> None:
    """Axis limits around ``points`` (and the base plane) with one scale on all three axes."""
    lo = np.minimum(points.min(axis=0), [np.inf, np.inf, 0.0]) - pad
    hi = points.max(axis=0) + pad
    lo[2] = min(lo[2] + pad, 0.0)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(tuple(hi - lo))


def draw_top_view(
    ax: Any,
    model: Any,
    pose: Pose,
    *,
    limits: MotorLimits | None = None,
    margin: SingularityMargin | None = None,
    path: Pose | None = None,
) -> RobotGeometry:
    """Draw the base plane from above on the 2-D axes ``ax``: the limb bases (feet) at ``pose``,
    the feet's travel rectangles and foot regions (Tsai-Tahmasebi), the platform's outline
    projected, and, when ``path`` (a batch of poses) is given, the path of every foot and of
    the platform point."""
    g = robot_geometry(model, pose)
    inv = np.asarray(model.inverse_margins(pose), dtype=float).reshape(-1)
    n = len(g.limb_bases)
    if g.planar_feet:
        for i, box in enumerate(_travel_boxes(limits, n)):
            if box is not None:
                ax.fill(box[:, 0], box[:, 1], color=f"C{i}", alpha=0.08)
                ax.plot(box[:, 0], box[:, 1], color=f"C{i}", lw=0.8)
        for i, region in enumerate(() if limits is None else (limits.foot_regions or ())):
            xy = _region_outline(region)
            ax.fill(xy[:, 0], xy[:, 1], color=f"C{i}", alpha=0.15)
            ax.plot(xy[:, 0], xy[:, 1], color=f"C{i}", lw=1.2, ls=":")
    if path is not None and len(path):
        pp = np.asarray(path.position)
        ax.plot(pp[:, 0], pp[:, 1], color="k", lw=1, alpha=0.6, label="platform point")
        if g.planar_feet:
            q = np.asarray(model.inverse_kinematics(path), dtype=float).reshape(len(path), -1)
            for i in range(n):
                ax.plot(q[:, 2 * i], q[:, 2 * i + 1], color=f"C{i}", lw=1.4, label=f"foot {i + 1}")
    outline = np.vstack([g.platform_outline, g.platform_outline[:1]])
    ax.plot(outline[:, 0], outline[:, 1], color="k", lw=1.0)
    bound = None if margin is None else margin.inverse
    for i in range(n):
        a, b = g.limb_bases[i], g.limb_tops[i]
        style = _limb_style(inv[min(i, len(inv) - 1)], bound)
        style["lw"] = style["lw"] - 1.5
        ax.plot([a[0], b[0]], [a[1], b[1]], **style)
        ax.plot(a[0], a[1], "o", color=f"C{i}", mec="k", ms=8)
        ax.annotate(f"{i + 1}", a[:2], xytext=(5, 5), textcoords="offset points", fontsize=8)
    ax.plot(*pose.position[:2], "k+", ms=10)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(alpha=0.3)
    if path is not None and len(path):
        ax.legend(fontsize="small", loc="best")
    return g


def robot_figure(
    model: Any,
    pose: Pose,
    *,
    limits: MotorLimits | None = None,
    margin: SingularityMargin | None = None,
    path: Pose | None = None,
    title: str = "",
) -> Any:
    """A figure with the 3-D drawing (left), the top view (right) and the margin colour bar."""
    from matplotlib import colormaps
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize

    fig, _ = figure(1, 1, size=(12.0, 5.6))
    fig.clear()
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    ax2 = fig.add_subplot(1, 2, 2)
    draw_robot(ax3, model, pose, limits=limits, margin=margin)
    draw_top_view(ax2, model, pose, limits=limits, margin=margin, path=path)
    inv = np.asarray(model.inverse_margins(pose), dtype=float).reshape(-1)
    fwd = float(model.forward_margin(pose))
    ax3.set_title(f"min inverse margin {inv.min():.3f}, forward margin {fwd:.3f}", fontsize=9)
    ax2.set_title("top view of the base plane", fontsize=9)
    sm = ScalarMappable(Normalize(0, 1), colormaps[MARGIN_CMAP])
    fig.colorbar(sm, ax=[ax3, ax2], label="margin (limbs: inverse, platform: forward)", shrink=0.7)
    if title:
        fig.suptitle(title)
    return fig
