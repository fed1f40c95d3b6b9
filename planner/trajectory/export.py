"""Trajectory files for other tools, and the loaders that read them back.

Formats
-------
* **CSV** (:func:`write_csv`): one row per sample; the header names each column with its unit,
  motor columns by the model's motor names (``foot1_x_m``, ``foot1_x_velocity_m_per_s``,
  ``foot1_x_acceleration_m_per_s2``, ...), then ``px_m .. pz_m``, the orientation as a unit
  quaternion ``quat_x .. quat_w`` (scalar last, ROS and SciPy order, ``w >= 0``) and as a
  rotation vector ``rx_rad .. rz_rad``, the twist ``wx_rad_per_s .. vz_m_per_s``,
  ``inverse_margin{i}`` and ``forward_margin``. Numbers are written in Python's shortest
  round-trip form, so a file read back gives the same doubles.
* **NPZ** (:func:`write_npz`): the same arrays (``times``, ``q``, ``qdot``, ``qddot``,
  ``position``, ``rotation``, ``quaternion``, ``rotvec``, ``twist``, ``inverse_margins``,
  ``forward_margin``, ``rate``), plus ``joint_names`` (a string array) and ``metadata``, a JSON
  string with the units of every array, the joint names, the robot, the scenario and the rate.
  No pickled objects: ``numpy.load`` reads it with ``allow_pickle=False``.
* **JointTrajectory** (:func:`joint_trajectory`, :func:`write_joint_trajectory`): the shape of
  ROS ``trajectory_msgs/JointTrajectory`` as YAML or JSON, ``joint_names`` and ``points`` with
  ``positions``, ``velocities``, ``accelerations`` and ``time_from_start`` as integer ``sec`` and
  ``nanosec``. The YAML is written by a small emitter for this one structure (block mappings,
  flow sequences of numbers, every float with a decimal point so YAML 1.1 readers such as PyYAML
  read floats, not strings); no YAML library is needed to write it.

Units: motor coordinates in ``MOTOR_UNIT`` (metres: every shipped robot has prismatic motors),
their rates per second and per second squared; times in s; positions in m; angles in rad.

:func:`load_csv` and :func:`load_npz` return a :class:`SampledTrajectory`, a
:class:`~planner.trajectory.result.Trajectory` that reproduces the written samples at their
times and interpolates between them (:class:`SampledTrajectory`).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from screwkin.pose import Pose, exp_so3

from ..errors import InvalidArgumentError
from ._interp import hermite_coefficients, polynomial_derivatives
from .result import KnotTrajectory, Trajectory, TrajectorySample

__all__ = [
    "FORMAT_VERSION",
    "MOTOR_UNIT",
    "SampledTrajectory",
    "csv_columns",
    "joint_names",
    "joint_trajectory",
    "joint_trajectory_yaml",
    "load_csv",
    "load_npz",
    "units",
    "write_csv",
    "write_joint_trajectory",
    "write_npz",
]

#: Unit of the motor coordinates of the shipped robots (all prismatic).
MOTOR_UNIT = "m"
#: Version of the NPZ ``metadata`` layout.
FORMAT_VERSION = 1

_POSE_COLUMNS: tuple[str, ...] = ("px_m", "py_m", "pz_m", "quat_x", "quat_y", "quat_z", "quat_w")
_POSE_COLUMNS += ("rx_rad", "ry_rad", "rz_rad")
_POSE_COLUMNS += ("wx_rad_per_s", "wy_rad_per_s", "wz_rad_per_s")
_POSE_COLUMNS += ("vx_m_per_s", "vy_m_per_s", "vz_m_per_s")


def joint_names(model: Any, n: int | None = None) -> tuple[str, ...]:
    """The model's ``motor_names`` (every shipped model has them); ``motor1 .. motorN`` for a
    model that does not name its motors (``n`` defaults to ``model.n_motors``)."""
    names = getattr(model, "motor_names", None)
    if names is not None:
        return tuple(str(s) for s in names)
    n = int(model.n_motors) if n is None else n
    return tuple(f"motor{j + 1}" for j in range(n))


def units(names: Sequence[str]) -> dict[str, str]:
    """Units of the NPZ arrays (and of the JSON metadata)."""
    u = MOTOR_UNIT
    return {
        "times": "s",
        "q": u,
        "qdot": f"{u}/s",
        "qddot": f"{u}/s^2",
        "position": "m",
        "rotation": "1",
        "quaternion": "1 (x, y, z, w)",
        "rotvec": "rad",
        "twist": "rad/s (omega), m/s (v_P)",
        "inverse_margins": "1",
        "forward_margin": "1",
        "rate": "Hz",
    }


def csv_columns(names: Sequence[str], n_limbs: int) -> list[str]:
    """The CSV header for motors ``names`` and ``n_limbs`` inverse margins."""
    u = MOTOR_UNIT
    cols = ["t_s"]
    cols += [f"{n}_{u}" for n in names]
    cols += [f"{n}_velocity_{u}_per_s" for n in names]
    cols += [f"{n}_acceleration_{u}_per_s2" for n in names]
    cols += list(_POSE_COLUMNS)
    cols += [f"inverse_margin{i}" for i in range(n_limbs)]
    cols.append("forward_margin")
    return cols


def _table(smp: TrajectorySample) -> np.ndarray:
    return np.column_stack(
        [
            smp.times,
            smp.q,
            smp.qdot,
            smp.qddot,
            smp.poses.position,
            smp.poses.as_quaternion(),
            smp.poses.rotvec(),
            smp.twists,
            smp.inverse_margins,
            smp.forward_margin,
        ]
    )


def write_csv(smp: TrajectorySample, path: str | Path, names: Sequence[str]) -> Path:
    """Write the CSV of ``smp`` (module docstring) with motor names ``names``."""
    path = Path(path)
    header = csv_columns(names, smp.inverse_margins.shape[1])
    lines = [",".join(header)]
    lines += [",".join(repr(v) for v in row) for row in _table(smp).tolist()]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def _metadata(
    names: Sequence[str], rate: float | None, robot: str | None, scenario: str | None
) -> dict[str, Any]:
    return {
        "format_version": FORMAT_VERSION,
        "joint_names": list(names),
        "motor_unit": MOTOR_UNIT,
        "units": units(names),
        "robot": robot,
        "scenario": scenario,
        "rate_hz": rate,
    }


def write_npz(
    smp: TrajectorySample,
    path: str | Path,
    names: Sequence[str],
    rate: float | None,
    *,
    robot: str | None = None,
    scenario: str | None = None,
) -> Path:
    """Write the NPZ of ``smp`` (module docstring) with names and metadata."""
    meta = _metadata(names, rate, robot, scenario)
    np.savez(
        path,
        times=smp.times,
        q=smp.q,
        qdot=smp.qdot,
        qddot=smp.qddot,
        position=smp.poses.position,
        rotation=smp.poses.rotation,
        quaternion=smp.poses.as_quaternion(),
        rotvec=smp.poses.rotvec(),
        twist=smp.twists,
        inverse_margins=smp.inverse_margins,
        forward_margin=smp.forward_margin,
        rate=np.float64(np.nan if rate is None else rate),
        joint_names=np.array(list(names), dtype=str),
        metadata=np.array(json.dumps(meta)),
    )
    return Path(path)


# --------------------------------------------------------------------------------------------
# JointTrajectory


def _duration(t: float) -> dict[str, int]:
    """``{"sec", "nanosec"}`` of ``t >= 0`` seconds, nanoseconds rounded."""
    total = round(float(t) * 1e9)
    return {"sec": int(total // 1_000_000_000), "nanosec": int(total % 1_000_000_000)}


def joint_trajectory(smp: TrajectorySample, names: Sequence[str]) -> dict[str, Any]:
    """``smp`` as a ``trajectory_msgs/JointTrajectory``-shaped dict (plain Python numbers)."""
    names = list(names)
    if len(names) != smp.q.shape[1]:
        raise InvalidArgumentError(
            "names", f"expected {smp.q.shape[1]} joint names, got {len(names)}"
        )
    points = [
        {
            "positions": q,
            "velocities": v,
            "accelerations": a,
            "time_from_start": _duration(t),
        }
        for t, q, v, a in zip(
            smp.times.tolist(), smp.q.tolist(), smp.qdot.tolist(), smp.qddot.tolist(), strict=True
        )
    ]
    return {
        "header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": "base"},
        "joint_names": names,
        "points": points,
    }


def _yaml_float(x: float) -> str:
    """A float that YAML 1.1 and 1.2 readers both take as a float (shortest round trip)."""
    if math.isnan(x):
        return ".nan"
    if math.isinf(x):
        return ".inf" if x > 0 else "-.inf"
    r = repr(float(x))
    mantissa, _, exponent = r.partition("e")
    if "." not in mantissa:
        mantissa += ".0"
    if exponent:
        sign = "-" if exponent.startswith("-") else "+"
        return f"{mantissa}e{sign}{exponent.lstrip('+-')}"
    return mantissa


def _yaml_scalar(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return _yaml_float(v)
    return json.dumps(str(v))  # a double-quoted JSON string is a valid YAML scalar


def _yaml_lines(v: Any, indent: int) -> list[str]:
    pad = " " * indent
    lines: list[str] = []
    if isinstance(v, dict):
        for key, val in v.items():
            if isinstance(val, dict):
                lines.append(f"{pad}{key}:")
                lines += _yaml_lines(val, indent + 2)
            elif isinstance(val, list) and val and isinstance(val[0], dict):
                lines.append(f"{pad}{key}:")
                for item in val:
                    sub = _yaml_lines(item, indent + 4)
                    lines.append(f"{pad}  - {sub[0].lstrip()}")
                    lines += sub[1:]
            elif isinstance(val, list):
                lines.append(f"{pad}{key}: [{', '.join(_yaml_scalar(x) for x in val)}]")
            else:
                lines.append(f"{pad}{key}: {_yaml_scalar(val)}")
        return lines
    raise InvalidArgumentError("document", f"cannot write a {type(v).__name__} at the top level")


def joint_trajectory_yaml(doc: dict[str, Any]) -> str:
    """YAML text of a :func:`joint_trajectory` document."""
    return "\n".join(_yaml_lines(doc, 0)) + "\n"


def write_joint_trajectory(smp: TrajectorySample, path: str | Path, names: Sequence[str]) -> Path:
    """Write :func:`joint_trajectory` of ``smp`` as YAML (``.yaml``/``.yml``) or JSON (``.json``).

    Raises
    ------
    InvalidArgumentError
        For another file suffix.
    """
    path = Path(path)
    doc = joint_trajectory(smp, names)
    suffix = path.suffix.lower()
    if suffix in (".yaml", ".yml"):
        path.write_text(joint_trajectory_yaml(doc), encoding="utf-8")
    elif suffix == ".json":
        path.write_text(json.dumps(doc, allow_nan=False) + "\n", encoding="utf-8")
    else:
        raise InvalidArgumentError(
            "path", f"{path.name}: use a .yaml, .yml or .json file for a JointTrajectory"
        )
    return path


# --------------------------------------------------------------------------------------------
# loading


class SampledTrajectory(Trajectory):
    """A trajectory given by samples, as read back from a CSV or NPZ file.

    At the sample times it returns the stored values exactly (a CSV's rotations are rebuilt
    from its quaternions, to rounding). Between samples ``k`` and ``k + 1``: the pose is the
    SE(3) Hermite cubic of :class:`~planner.trajectory.result.KnotTrajectory` through the
    sampled poses and twists; each motor coordinate is the quintic Hermite polynomial through
    its sampled ``q, qdot, qddot`` (so ``qdot`` and ``qddot`` are its exact derivatives); the
    margins are interpolated linearly. No model is needed; ``model`` is kept for callers that
    evaluate more (the checker, a controller).

    Attributes
    ----------
    joint_names
        The motor names of the file.
    metadata
        ``robot``, ``scenario``, ``rate_hz``, ``units``, ... (NPZ; from the CSV only names).
    """

    def __init__(
        self,
        smp: TrajectorySample,
        joint_names: Sequence[str],
        metadata: dict[str, Any] | None = None,
        model: Any = None,
    ) -> None:
        t = np.asarray(smp.times, dtype=float)
        if t.ndim != 1 or len(t) < 2 or np.any(np.diff(t) <= 0) or abs(t[0]) > 1e-12:
            raise InvalidArgumentError(
                "times", "a sampled trajectory needs at least two increasing times from 0 s"
            )
        self.model = model
        self.samples = smp
        self._joint_names = tuple(joint_names)
        self.metadata = dict(metadata or {})
        self._poses = KnotTrajectory(None, t, smp.poses, smp.twists)
        h = np.diff(t)
        self._h = h
        q, v, a = smp.q, smp.qdot, smp.qddot
        self._motor = hermite_coefficients([q[:-1], v[:-1], a[:-1]], [q[1:], v[1:], a[1:]], h)

    @property
    def joint_names(self) -> tuple[str, ...]:
        """The motor names of the file."""
        return self._joint_names

    @property
    def duration(self) -> float:
        return float(self.samples.times[-1])

    @property
    def knot_times(self) -> np.ndarray:
        return self.samples.times.copy()

    def _at_samples(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Which of ``t`` are sample times (``hit``), and their sample indices."""
        ts = self.samples.times
        idx = np.clip(np.searchsorted(ts, t), 0, len(ts) - 1)
        return ts[idx] == t, idx

    def _pose_twist(self, t: np.ndarray) -> tuple[Pose, np.ndarray]:
        poses, tw = self._poses._pose_twist(t)
        hit, idx = self._at_samples(t)
        if not hit.any():
            return poses, tw
        smp = self.samples
        p, R = poses.position.copy(), poses.rotation.copy()
        p[hit], R[hit], tw[hit] = (
            smp.poses.position[idx[hit]],
            smp.poses.rotation[idx[hit]],
            smp.twists[idx[hit]],
        )
        return Pose(p, R), tw

    def _motors(self, t: np.ndarray) -> tuple[Pose, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        poses, tw = self._pose_twist(t)
        ts = self.samples.times
        k = np.clip(np.searchsorted(ts, t, side="right") - 1, 0, len(self._h) - 1)
        u = np.clip((t - ts[k]) / self._h[k], 0.0, 1.0)
        q, qdot, qddot = polynomial_derivatives(self._motor[k], u, self._h[k])
        # at a sample time, the sample itself (the polynomial's end value has rounding error
        # amplified by 1/h^2 in qddot on a short last segment)
        hit, idx = self._at_samples(t)
        smp = self.samples
        q[hit], qdot[hit], qddot[hit] = smp.q[idx[hit]], smp.qdot[idx[hit]], smp.qddot[idx[hit]]
        return poses, tw, q, qdot, qddot

    def sample(self, times: Any) -> TrajectorySample:
        """Poses, motors and twists at ``times`` (s); margins interpolated from the file."""
        t, _ = self._times(times)
        poses, twists, q, qdot, qddot = self._motors(t)
        ts = self.samples.times
        inv = np.stack(
            [np.interp(t, ts, m) for m in self.samples.inverse_margins.T], axis=-1
        ).reshape(len(t), -1)
        fwd = np.interp(t, ts, self.samples.forward_margin)
        return TrajectorySample(t, poses, q, qdot, qddot, twists, inv, fwd)


def _split_names(header: list[str], path: Path) -> tuple[tuple[str, ...], int]:
    if not header or header[0] != "t_s" or "px_m" not in header:
        raise InvalidArgumentError(
            "path", f"{path}: not a screwplan trajectory CSV (expected t_s, ..., px_m, ...)"
        )
    n3 = header.index("px_m") - 1
    if n3 <= 0 or n3 % 3:
        raise InvalidArgumentError("path", f"{path}: expected 3 columns per motor before px_m")
    n = n3 // 3
    suffix = f"_{MOTOR_UNIT}"
    names = tuple(c.removesuffix(suffix) for c in header[1 : n + 1])
    return names, n


def _rotation(quat: np.ndarray | None, rotvec: np.ndarray | None) -> np.ndarray:
    if quat is not None:
        return Pose.from_quaternion(np.zeros((len(quat), 3)), quat).rotation
    return exp_so3(rotvec)


def load_csv(path: str | Path, model: Any = None) -> SampledTrajectory:
    """Read a trajectory CSV written by :func:`write_csv` (or ``Trajectory.to_csv``).

    Raises
    ------
    InvalidArgumentError
        When the file is missing or its header is not that of a trajectory CSV.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise InvalidArgumentError("path", f"{path}: cannot read ({exc.strerror})") from None
    first, _, body = text.partition("\n")
    header = first.strip().split(",")
    names, n = _split_names(header, path)
    data = np.loadtxt(body.splitlines(), delimiter=",", ndmin=2)
    if data.shape[1] != len(header):
        raise InvalidArgumentError(
            "path", f"{path}: rows have {data.shape[1]} values for {len(header)} columns"
        )
    col = {c: i for i, c in enumerate(header)}

    def cols(keys: Sequence[str]) -> np.ndarray:
        return data[:, [col[k] for k in keys]]

    quat = cols(_POSE_COLUMNS[3:7]) if "quat_w" in col else None
    rotvec = cols(_POSE_COLUMNS[7:10]) if quat is None else None
    inv_keys = [c for c in header if c.startswith("inverse_margin")]
    smp = TrajectorySample(
        times=data[:, 0],
        poses=Pose(cols(_POSE_COLUMNS[:3]), _rotation(quat, rotvec)),
        q=data[:, 1 : n + 1],
        qdot=data[:, n + 1 : 2 * n + 1],
        qddot=data[:, 2 * n + 1 : 3 * n + 1],
        twists=cols(_POSE_COLUMNS[10:16]),
        inverse_margins=cols(inv_keys),
        forward_margin=data[:, col["forward_margin"]],
    )
    return SampledTrajectory(smp, names, {"joint_names": list(names)}, model)


def load_npz(path: str | Path, model: Any = None) -> SampledTrajectory:
    """Read a trajectory NPZ written by :func:`write_npz` (or ``Trajectory.to_npz``).

    Raises
    ------
    InvalidArgumentError
        When the file is missing or lacks the trajectory arrays.
    """
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (OSError, ValueError) as exc:
        raise InvalidArgumentError("path", f"{path}: cannot read an NPZ file ({exc})") from None
    need = ("times", "q", "qdot", "qddot", "position", "rotation", "twist")
    missing = [k for k in need if k not in arrays]
    if missing:
        raise InvalidArgumentError("path", f"{path}: not a trajectory NPZ (missing {missing})")
    meta = json.loads(str(arrays["metadata"])) if "metadata" in arrays else {}
    n = arrays["q"].shape[1]
    names = tuple(arrays["joint_names"].tolist()) if "joint_names" in arrays else None
    names = names or tuple(f"motor{j + 1}" for j in range(n))
    smp = TrajectorySample(
        times=arrays["times"],
        poses=Pose(arrays["position"], arrays["rotation"]),
        q=arrays["q"],
        qdot=arrays["qdot"],
        qddot=arrays["qddot"],
        twists=arrays["twist"],
        inverse_margins=arrays["inverse_margins"].reshape(len(arrays["times"]), -1),
        forward_margin=arrays["forward_margin"],
    )
    return SampledTrajectory(smp, names, meta, model)
