"""Interop: Pose quaternions, the JointTrajectory export, CSV/NPZ round trips through the loaders,
and the motor names of every model."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from planner.errors import InvalidArgumentError
from planner.trajectory import Trajectory
from planner.trajectory.export import (
    SampledTrajectory,
    _yaml_float,
    joint_trajectory,
    joint_trajectory_yaml,
)
from planner.trajectory.path import PathTiming
from screwkin import Pose
from screwkin.errors import InvalidInputError
from screwkin.manipulators.gough_stewart.model import GoughStewart
from screwkin.manipulators.three_rps.model import ThreeRPS
from screwkin.manipulators.tsai_tahmasebi.model import TsaiTahmasebi

# --------------------------------------------------------------------------- quaternions


def test_quaternion_round_trip_against_scipy():
    """from_quaternion gives scipy's matrix; as_quaternion gives scipy's quaternion up to sign,
    with w >= 0, also at angles near pi and zero (Shepperd's branches)."""
    r = Rotation.random(500, random_state=3)
    extra = Rotation.from_rotvec(
        [[np.pi, 0, 0], [0, np.pi - 1e-9, 0], [0, 0, 1e-12], [1, 1, 1], [0, 0, 0]]
    )
    r = Rotation.concatenate([r, extra])
    quat = r.as_quat()  # scalar last
    poses = Pose.from_quaternion(np.zeros((len(r), 3)), quat)
    np.testing.assert_allclose(poses.rotation, r.as_matrix(), atol=2e-15)
    back = poses.as_quaternion()
    assert np.all(back[:, 3] >= 0)
    sign = np.where(np.sum(back * quat, axis=1) < 0, -1.0, 1.0)
    np.testing.assert_allclose(back, sign[:, None] * quat, atol=2e-15)
    # and from scipy's side: the matrix of our quaternion is the pose's rotation
    np.testing.assert_allclose(Rotation.from_quat(back).as_matrix(), poses.rotation, atol=2e-15)


def test_quaternion_single_pose_and_normalisation():
    q = np.array([0.1, -0.2, 0.3, 0.9])
    pose = Pose.from_quaternion([1.0, 2.0, 3.0], 2 * q)  # not unit: normalised
    np.testing.assert_allclose(pose.rotation, Rotation.from_quat(q).as_matrix(), atol=1e-15)
    np.testing.assert_allclose(pose.as_quaternion(), q / np.linalg.norm(q), atol=1e-15)
    np.testing.assert_array_equal(pose.position, [1.0, 2.0, 3.0])
    with pytest.raises(InvalidInputError, match="quaternion"):
        Pose.from_quaternion(np.zeros(3), np.zeros(4))
    with pytest.raises(InvalidInputError, match="quaternion"):
        Pose.from_quaternion(np.zeros(3), [0.0, 0.0, 1.0])


# --------------------------------------------------------------------------- models


@pytest.mark.parametrize(
    ("model", "names"),
    [
        (
            TsaiTahmasebi.symmetric(),
            ("foot1_x", "foot1_y", "foot2_x", "foot2_y", "foot3_x", "foot3_y"),
        ),
        (GoughStewart.symmetric(), tuple(f"leg{i}" for i in range(1, 7))),
        (ThreeRPS.symmetric(), ("leg1", "leg2", "leg3")),
    ],
)
def test_motor_names(model, names):
    assert model.motor_names == names
    assert len(model.motor_names) == model.n_motors


# --------------------------------------------------------------------------- exports


@pytest.fixture(scope="module")
def tt_trajectory():
    """A Tsai-Tahmasebi trajectory along a short straight path with a turn about z."""
    model = TsaiTahmasebi.symmetric()
    s = np.linspace(0, 1, 7)
    poses = Pose.from_rotvec(
        np.stack([0.04 * s, 0.02 * s, np.full_like(s, 0.17)], axis=1),
        np.stack([np.zeros_like(s), np.zeros_like(s), 0.4 * s], axis=1),
    )
    timing = PathTiming.from_sdot_squared(np.linspace(0, 1, 9), [0, 2, 4, 4, 4, 4, 4, 2, 0])
    return Trajectory.from_path(model, poses, timing)


def _same_sample(a, b, atol=0.0):
    np.testing.assert_array_equal(a.times, b.times)
    for key in ("q", "qdot", "qddot", "twists", "inverse_margins", "forward_margin"):
        np.testing.assert_allclose(getattr(a, key), getattr(b, key), rtol=0, atol=atol, err_msg=key)
    np.testing.assert_allclose(a.poses.position, b.poses.position, rtol=0, atol=atol)
    np.testing.assert_allclose(a.poses.rotation, b.poses.rotation, rtol=0, atol=atol + 1e-15)


def test_csv_round_trip(tmp_path, tt_trajectory):
    traj, rate = tt_trajectory, 200.0
    traj.to_csv(tmp_path / "t.csv", rate)
    with open(tmp_path / "t.csv") as f:
        header = next(csv.reader(f))
    assert header[1:3] == ["foot1_x_m", "foot1_y_m"]
    assert "foot3_y_acceleration_m_per_s2" in header and "quat_w" in header
    loaded = Trajectory.from_csv(tmp_path / "t.csv")
    assert isinstance(loaded, SampledTrajectory)
    assert loaded.joint_names == TsaiTahmasebi.motor_names
    assert loaded.duration == traj.duration
    original = traj.sample_at_rate(rate)
    _same_sample(loaded.sample_at_rate(rate), original, atol=1e-15)
    # the CSV's quaternion columns are the poses' quaternions (checked through scipy)
    data = np.loadtxt(tmp_path / "t.csv", delimiter=",", skiprows=1)
    quat = data[:, header.index("quat_x") : header.index("quat_w") + 1]
    np.testing.assert_allclose(
        Rotation.from_quat(quat).as_matrix(), original.poses.rotation, atol=1e-15
    )
    # writing the loaded trajectory again gives the same table (the orientation columns to
    # rounding: they pass through a rotation matrix)
    loaded.to_csv(tmp_path / "again.csv", rate)
    again = np.loadtxt(tmp_path / "again.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose(again, data, rtol=0, atol=1e-15)
    assert (tmp_path / "again.csv").read_text().splitlines()[0] == ",".join(header)


def test_npz_round_trip_and_metadata(tmp_path, tt_trajectory):
    traj, rate = tt_trajectory, 250.0
    traj.to_npz(tmp_path / "t.npz", rate, robot="tsai_tahmasebi", scenario="demo")
    with np.load(tmp_path / "t.npz", allow_pickle=False) as z:
        meta = json.loads(str(z["metadata"]))
        assert z["joint_names"].tolist() == list(TsaiTahmasebi.motor_names)
        assert z["quaternion"].shape == (len(z["times"]), 4)
    assert meta["robot"] == "tsai_tahmasebi" and meta["scenario"] == "demo"
    assert meta["rate_hz"] == rate and meta["units"]["qdot"] == "m/s"
    assert meta["joint_names"] == list(TsaiTahmasebi.motor_names)
    loaded = Trajectory.from_npz(tmp_path / "t.npz")
    assert loaded.metadata["scenario"] == "demo"
    _same_sample(loaded.sample_at_rate(rate), traj.sample_at_rate(rate))


def test_loaded_trajectory_interpolates_between_samples(tmp_path, tt_trajectory):
    """Between samples the loaded trajectory stays close to the original (cubic poses, quintic
    motors), and its motor rates are the derivatives of its positions (central differences)."""
    traj = tt_trajectory
    traj.to_npz(tmp_path / "t.npz", 100.0)
    loaded = Trajectory.from_npz(tmp_path / "t.npz")
    t = np.linspace(0.003, traj.duration - 0.003, 301)
    a, b = loaded.sample(t), traj.sample(t)
    np.testing.assert_allclose(a.q, b.q, atol=5e-6)  # 100 Hz; the timing has acceleration steps
    np.testing.assert_allclose(a.poses.position, b.poses.position, atol=5e-6)
    h = 1e-5
    qp, qm = loaded.sample(t + h).q, loaded.sample(t - h).q
    np.testing.assert_allclose((qp - qm) / (2 * h), a.qdot, atol=1e-6)


def test_joint_trajectory_yaml_and_json(tmp_path, tt_trajectory):
    yaml = pytest.importorskip("yaml")
    traj, rate = tt_trajectory, 100.0
    smp = traj.sample_at_rate(rate)
    traj.to_joint_trajectory(tmp_path / "jt.yaml", rate)
    traj.to_joint_trajectory(tmp_path / "jt.json", rate)
    from_yaml = yaml.safe_load((tmp_path / "jt.yaml").read_text())
    from_json = json.loads((tmp_path / "jt.json").read_text())
    assert from_yaml == from_json
    assert from_yaml["joint_names"] == list(TsaiTahmasebi.motor_names)
    pts = from_yaml["points"]
    assert len(pts) == len(smp.times)
    np.testing.assert_array_equal([p["positions"] for p in pts], smp.q)
    np.testing.assert_array_equal([p["velocities"] for p in pts], smp.qdot)
    np.testing.assert_array_equal([p["accelerations"] for p in pts], smp.qddot)
    t = [p["time_from_start"]["sec"] + 1e-9 * p["time_from_start"]["nanosec"] for p in pts]
    np.testing.assert_allclose(t, smp.times, atol=1e-9)
    assert all(isinstance(p["time_from_start"]["nanosec"], int) for p in pts)
    assert all(0 <= p["time_from_start"]["nanosec"] < 10**9 for p in pts)
    with pytest.raises(InvalidArgumentError, match=r"\.yaml"):
        traj.to_joint_trajectory(tmp_path / "jt.txt", rate)


@pytest.mark.parametrize(
    "x", [0.0, -0.0, 1.0, 1e-5, -2.5e-300, 1e22, 123456789.0, 0.1, float("inf"), float("nan")]
)
def test_yaml_floats_are_floats_for_yaml_1_1(x):
    """PyYAML (YAML 1.1) reads ``1e-05`` as a string; the emitter writes ``1.0e-05``."""
    yaml = pytest.importorskip("yaml")
    v = yaml.safe_load(f"v: {_yaml_float(x)}")["v"]
    assert isinstance(v, float)
    assert v == x or (np.isnan(x) and np.isnan(v))


def test_joint_trajectory_needs_one_name_per_motor(tt_trajectory):
    smp = tt_trajectory.sample_at_rate(50.0)
    with pytest.raises(InvalidArgumentError, match="6 joint names"):
        joint_trajectory(smp, ["a"])
    text = joint_trajectory_yaml(joint_trajectory(smp, [f"j{i}" for i in range(6)]))
    assert text.startswith("header:") and "joint_names:" in text


def test_loaders_name_bad_files(tmp_path):
    (tmp_path / "x.csv").write_text("a,b\n1,2\n")
    with pytest.raises(InvalidArgumentError, match="not a screwplan trajectory CSV"):
        Trajectory.from_csv(tmp_path / "x.csv")
    with pytest.raises(InvalidArgumentError, match="cannot read"):
        Trajectory.from_csv(tmp_path / "missing.csv")
    np.savez(tmp_path / "x.npz", a=np.zeros(3))
    with pytest.raises(InvalidArgumentError, match="missing"):
        Trajectory.from_npz(tmp_path / "x.npz")
