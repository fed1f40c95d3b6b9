"""Drawings and animations of every shipped model: the drawn points are the model's, files are
written without warnings, and an animation has the frames asked for."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from PIL import Image

from planner.app.animate import animate, frame_indices
from planner.app.draw import draw_robot, robot_figure, robot_geometry
from planner.app.plots import figure, save
from planner.errors import InvalidArgumentError
from planner.limits import FootDisk, MotorLimits, SingularityMargin
from screwkin import Pose
from screwkin.manipulators.gough_stewart.model import GoughStewart
from screwkin.manipulators.three_rps.model import ThreeRPS
from screwkin.manipulators.tsai_tahmasebi.model import TsaiTahmasebi

TT = TsaiTahmasebi.symmetric()
GS = GoughStewart.symmetric()
RPS = ThreeRPS.symmetric()


def _tt_motion(n):
    s = np.linspace(0, 1, n)
    return Pose.from_rotvec(
        np.stack([0.05 * s, 0.02 * s, np.full(n, 0.17)], 1), np.stack([0 * s, 0 * s, 0.4 * s], 1)
    )


def _gs_motion(n):
    s = np.linspace(0, 1, n)
    return Pose.from_rotvec(
        np.stack([0.02 * s, 0 * s, 0.25 + 0.03 * s], 1), np.stack([0.1 * s, 0 * s, 0 * s], 1)
    )


def _rps_motion(n):
    s = np.linspace(0, 1, n)
    poses = [RPS.complete_pose(0.25 + 0.02 * v, 0.2 * v, -0.1 * v) for v in s]
    return Pose(np.stack([p.position for p in poses]), np.stack([p.rotation for p in poses]))


TT_LIMITS = MotorLimits(
    velocity=0.5,
    acceleration=5.0,
    lower=-0.45,
    upper=0.45,
    foot_regions=(
        FootDisk((0.0, 0.27), 0.08),
        FootDisk((-0.23, -0.14), 0.08),
        FootDisk((0.23, -0.14), 0.08),
    ),
)
LEG_LIMITS = MotorLimits(velocity=0.5, acceleration=5.0, lower=0.15, upper=0.4)
CASES = [(TT, _tt_motion, TT_LIMITS), (GS, _gs_motion, LEG_LIMITS), (RPS, _rps_motion, LEG_LIMITS)]
IDS = ["tsai_tahmasebi", "gough_stewart", "three_rps"]


@pytest.mark.parametrize(("model", "motion", "limits"), CASES, ids=IDS)
def test_drawn_points_are_the_models(model, motion, limits):
    """Limb lengths between the drawn points are the IK's leg lengths (legs) or the limb
    lengths with the feet at the motor coordinates (Tsai-Tahmasebi)."""
    pose = motion(3)[1]
    g = robot_geometry(model, pose)
    q = np.asarray(model.inverse_kinematics(pose))
    lengths = np.linalg.norm(g.limb_tops - g.limb_bases, axis=1)
    if model is TT:
        np.testing.assert_allclose(g.limb_bases[:, :2].reshape(-1), q, atol=1e-15)
        np.testing.assert_allclose(g.limb_bases[:, 2], 0.0, atol=1e-15)
        np.testing.assert_allclose(lengths, TT.limb_lengths, rtol=1e-12)
    else:
        np.testing.assert_allclose(lengths, q, rtol=1e-12)
    np.testing.assert_allclose(g.limb_tops, pose.apply(model.platform_points), atol=1e-15)


@pytest.mark.parametrize(("model", "motion", "limits"), CASES, ids=IDS)
def test_drawing_is_written_without_warnings(tmp_path, model, motion, limits):
    poses = motion(20)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        fig = robot_figure(model, poses[0], limits=limits, margin=SingularityMargin(), path=poses)
        path = save(fig, tmp_path / "robot.png")
    with Image.open(path) as im:
        assert im.size[0] > 600 and im.size[1] > 300


@pytest.mark.parametrize(("model", "motion", "limits"), CASES, ids=IDS)
def test_animation_has_the_frames_asked_for(tmp_path, model, motion, limits):
    n = 25
    times = np.linspace(0.0, 1.2, n)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        anim = animate(
            tmp_path / "a.gif",
            model,
            times,
            motion(n),
            limits=limits,
            margin=SingularityMargin(),
            max_frames=3,
        )
    assert anim.frames == 3
    np.testing.assert_array_equal(anim.indices, [0, 12, 24])
    with Image.open(anim.path) as gif:
        assert gif.n_frames == 3
        first = np.asarray(gif.convert("RGB"))
        gif.seek(2)
        last = np.asarray(gif.convert("RGB"))
    assert np.any(first != last)  # the robot moved


def test_frame_indices_spread_in_time():
    t = np.r_[np.linspace(0, 1, 101), 1.0005]
    idx = frame_indices(t, 11)
    assert idx[0] == 0 and idx[-1] == len(t) - 1
    np.testing.assert_allclose(t[idx[:-1]], np.linspace(0, 1.0005, 11)[:-1], atol=0.011)
    assert len(frame_indices(t[:5], 50)) == 5


def test_bad_input_is_named(tmp_path):
    with pytest.raises(InvalidArgumentError, match="cannot draw"):
        robot_geometry(object(), Pose.identity())
    with pytest.raises(InvalidArgumentError, match="one numeric Pose"):
        robot_geometry(TT, _tt_motion(3))
    with pytest.raises(InvalidArgumentError, match=r"\.gif"):
        animate(tmp_path / "a.avi", TT, np.zeros(2), _tt_motion(2))
    _, axes = figure(1, 1, subplot_kw={"projection": "3d"})
    g = draw_robot(axes[0, 0], TT, _tt_motion(2)[0])
    assert g.planar_feet and g.top_joint == "revolute"
