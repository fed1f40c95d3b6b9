"""Platform dynamics: PlatformInertia checks, Newton-Euler against an independent one, the energy
balance along closed-form motions, motor accelerations, CasADi, batches, TOPP coefficients."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from screwkin import GRAVITY, PlatformInertia, Pose
from screwkin.dynamics import (
    acceleration_force_map,
    motion_forces,
    motor_accelerations,
    path_force_coefficients,
    platform_wrench,
    spatial_inertia,
)
from screwkin.errors import InvalidInputError
from screwkin.jacobian import motor_rates
from screwkin.manipulators import GoughStewart, ThreeRPS, TsaiTahmasebi
from screwkin.pose import exp_so3

seeds = st.integers(min_value=0, max_value=2**32 - 1)

TT = TsaiTahmasebi.symmetric(platform_radius=0.1, limb_length=0.25)
GS = GoughStewart.symmetric()
RPS = ThreeRPS.symmetric()


def random_inertia(rng: np.random.Generator) -> PlatformInertia:
    """A physical rigid body: principal moments obeying the triangle inequality, any axes."""
    m = rng.uniform(0.5, 5.0)
    k12 = rng.uniform(0.002, 0.02, 2)
    k = np.array([*k12, rng.uniform(abs(k12[0] - k12[1]), k12.sum())])
    Q = exp_so3(rng.normal(size=3))
    return PlatformInertia.from_com(m, Q @ np.diag(k) @ Q.T, rng.uniform(-0.03, 0.03, 3))


def tt_pose(rng: np.random.Generator) -> Pose:
    p = np.array([*rng.uniform(-0.02, 0.02, 2), rng.uniform(0.15, 0.19)])
    return Pose(p, exp_so3(rng.uniform(-0.15, 0.15, 3)))


def gs_pose(rng: np.random.Generator) -> Pose:
    p = np.array([*rng.uniform(-0.03, 0.03, 2), rng.uniform(0.22, 0.28)])
    return Pose(p, exp_so3(rng.uniform(-0.2, 0.2, 3)))


def rps_pose(rng: np.random.Generator) -> Pose:
    return RPS.complete_pose(rng.uniform(0.2, 0.3), *rng.uniform(-0.25, 0.25, 2))


def newton_euler_about_com(pose, twist, rate, inertia, gravity, external):
    """Independent Newton-Euler: parallel axis to the centre of mass by hand, Euler's equation
    about the centre of mass, the moment shifted to P, gravity and external wrench removed."""
    R, m = pose.rotation, inertia.mass
    c = inertia.com_offset
    Ic_body = inertia.inertia_about_P - m * (c @ c * np.eye(3) - np.outer(c, c))
    r = R @ c
    Ic = R @ Ic_body @ R.T
    w, alpha, a_P = twist[:3], rate[:3], rate[3:]
    a_c = a_P + np.cross(alpha, r) + np.cross(w, np.cross(w, r))
    F = m * a_c
    M_c = Ic @ alpha + np.cross(w, Ic @ w)
    M_P = M_c + np.cross(r, F)
    g = np.asarray(gravity)
    return np.concatenate([F - m * g - external[:3], M_P - np.cross(r, m * g) - external[3:]])


# -- PlatformInertia -------------------------------------------------------------------------------


def test_inertia_constructors_agree():
    Ic = np.diag([0.01, 0.02, 0.025])
    c = np.array([0.01, -0.02, 0.03])
    body = PlatformInertia.from_com(2.0, Ic, c)
    steiner = 2.0 * np.array(
        [[0.02**2 + 0.03**2, 0.01 * 0.02, -0.01 * 0.03],
         [0.01 * 0.02, 0.01**2 + 0.03**2, 0.02 * 0.03],
         [-0.01 * 0.03, 0.02 * 0.03, 0.01**2 + 0.02**2]]
    )  # fmt: skip
    np.testing.assert_allclose(body.inertia_about_P, Ic + steiner, atol=1e-15)
    np.testing.assert_allclose(body.inertia_about_com, Ic, atol=1e-15)
    point = PlatformInertia.point_mass(1.5, c)
    np.testing.assert_allclose(point.inertia_about_com, 0.0, atol=1e-15)
    assert PlatformInertia(1.0, np.eye(3) * 0.01).com_offset.tolist() == [0.0, 0.0, 0.0]


@pytest.mark.parametrize(
    ("mass", "inertia", "offset", "match"),
    [
        (0.0, np.eye(3), (0, 0, 0), "mass"),
        (-1.0, np.eye(3), (0, 0, 0), "mass"),
        (math.nan, np.eye(3), (0, 0, 0), "mass"),
        ("heavy", np.eye(3), (0, 0, 0), "mass"),
        (1.0, np.eye(2), (0, 0, 0), "inertia_about_P"),
        (1.0, [[1, 0.5, 0], [0, 1, 0], [0, 0, 1]], (0, 0, 0), "symmetric"),
        (1.0, np.diag([1.0, 1.0, -0.1]), (0, 0, 0), "semi-definite"),
        (1.0, np.diag([0.1, 0.1, 0.3]), (0, 0, 0), "triangle"),
        # about P this is a valid tensor, but it is less than the offset's own parallel-axis term
        (1.0, np.diag([0.01, 0.01, 0.01]), (0.2, 0, 0), "centre of mass"),
        (1.0, np.eye(3), (0, 0), "com_offset"),
    ],
)
def test_unphysical_inertias_are_refused(mass, inertia, offset, match):
    with pytest.raises(InvalidInputError, match=match):
        PlatformInertia(mass, inertia, offset)


def test_inertia_is_immutable():
    body = PlatformInertia(1.0, np.eye(3) * 0.01)
    with pytest.raises(ValueError, match="read-only"):
        body.inertia_about_P[0, 0] = 3.0


# -- Newton-Euler ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("model", "make"), [(TT, tt_pose), (GS, gs_pose), (RPS, rps_pose)], ids=["tt", "gs", "rps"]
)
@given(seed=seeds)
def test_inverse_dynamics_matches_an_independent_newton_euler(model, make, seed):
    rng = np.random.default_rng(seed)
    pose = make(rng)
    twist, rate = rng.normal(size=6), rng.normal(size=6) * 3
    inertia = random_inertia(rng)
    gravity = rng.normal(size=3) * 5
    external = rng.normal(size=6)
    expected = newton_euler_about_com(pose, twist, rate, inertia, gravity, external)
    w = platform_wrench(pose, twist, rate, inertia, gravity, external)
    np.testing.assert_allclose(w, expected, rtol=1e-12, atol=1e-12 * np.abs(expected).max())
    tau = model.inverse_dynamics(pose, twist, rate, inertia, gravity=gravity, external=external)
    np.testing.assert_allclose(tau, model.motor_forces(pose, expected), rtol=1e-10, atol=1e-10)


def test_default_gravity_holds_the_payload_up():
    pose = Pose(np.array([0.01, 0.0, 0.17]), exp_so3([0.05, 0.0, 0.1]))
    body = PlatformInertia.point_mass(2.0, (0.0, 0.0, 0.05))
    tau = TT.inverse_dynamics(pose, np.zeros(6), np.zeros(6), body)
    r = pose.rotation @ body.com_offset
    weight = 2.0 * np.asarray(GRAVITY)
    assert GRAVITY == (0.0, 0.0, -9.81)
    np.testing.assert_allclose(
        tau, TT.motor_forces(pose, np.concatenate([-weight, -np.cross(r, weight)])), atol=1e-12
    )


# -- along closed-form motions: accelerations and the energy balance -------------------------------


def _rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _ry(b: float) -> np.ndarray:
    c, s = math.cos(b), math.sin(b)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


class Motion:
    """``p(t)`` cubic, ``R(t) = R_z(gamma(t)) R_y(beta(t)) R_0`` with cubic angles, so that
    ``omega = gamma' z + beta' R_z y`` and
    ``alpha = gamma'' z + beta'' R_z y + beta' gamma' z x R_z y`` in closed form."""

    def __init__(self, rng: np.random.Generator, pose: Pose) -> None:
        self.p = [pose.position, *(rng.normal(size=(3, 3)) * [[0.1], [0.5], [2.0]])]
        self.gamma = rng.normal(size=4) * [0.0, 0.5, 2.0, 5.0]
        self.beta = rng.normal(size=4) * [0.0, 0.5, 2.0, 5.0]
        self.R0 = pose.rotation

    @staticmethod
    def _poly(c: np.ndarray, t: float) -> tuple:
        value = c[0] + c[1] * t + c[2] * t**2 / 2 + c[3] * t**3 / 6
        return value, c[1] + c[2] * t + c[3] * t**2 / 2, c[2] + c[3] * t

    def at(self, t: float) -> tuple[Pose, np.ndarray, np.ndarray]:
        p, v, a = self._poly(np.array(self.p), t)
        g, gd, gdd = self._poly(self.gamma, t)
        b, bd, bdd = self._poly(self.beta, t)
        z, y = np.array([0.0, 0.0, 1.0]), _rz(g) @ [0.0, 1.0, 0.0]
        omega = gd * z + bd * y
        alpha = gdd * z + bdd * y + bd * gd * np.cross(z, y)
        R = _rz(g) @ _ry(b) @ self.R0
        return Pose(p, R), np.concatenate([omega, v]), np.concatenate([alpha, a])


def _stencil(f, h: float):
    """First derivative at 0 by the five-point central stencil (error O(h^4))."""
    return (-f(2 * h) + 8 * f(h) - 8 * f(-h) + f(-2 * h)) / (12 * h)


@pytest.mark.parametrize(("model", "make"), [(TT, tt_pose), (GS, gs_pose)], ids=["tt", "gs"])
def test_motor_accelerations_are_the_second_derivative_of_the_inverse_kinematics(model, make):
    rng = np.random.default_rng(11)
    for _ in range(3):
        motion = Motion(rng, make(rng))
        pose, twist, rate = motion.at(0.0)
        qdot, qddot = motor_accelerations(model, pose, twist, rate)
        Jx, Jq = model.jacobians(pose)
        np.testing.assert_allclose(qdot, motor_rates(Jx, Jq, twist), rtol=1e-12, atol=1e-13)
        h = 1e-3
        q = [np.asarray(model.inverse_kinematics(motion.at(k * h)[0])) for k in (-2, -1, 0, 1, 2)]
        fd = (-q[4] + 16 * q[3] - 30 * q[2] + 16 * q[1] - q[0]) / (12 * h * h)
        np.testing.assert_allclose(qddot, fd, rtol=1e-6, atol=1e-8)


@pytest.mark.parametrize(("model", "make"), [(TT, tt_pose), (GS, gs_pose)], ids=["tt", "gs"])
@given(seed=seeds)
def test_motor_power_is_the_rate_of_the_energy(model, make, seed):
    """``tau . qdot + P_ext = d/dt (T_platform + T_carriages + V_gravity)`` along a motion,
    the derivative by finite differences of the energy: checks the Newton-Euler wrench, the
    statics and the carriages' ``m_j qddot_j`` together, without any of their formulas."""
    rng = np.random.default_rng(seed)
    motion = Motion(rng, make(rng))
    inertia = random_inertia(rng)
    gravity = np.array([0.0, 0.0, -9.81]) + rng.normal(size=3)
    external = rng.normal(size=6)
    carriages = rng.uniform(0.0, 2.0, model.n_motors)
    m, c = inertia.mass, inertia.com_offset
    Ic_body = inertia.inertia_about_com

    def energy(t: float) -> float:
        pose, twist, _ = motion.at(t)
        R, w, v = pose.rotation, twist[:3], twist[3:]
        r = R @ c
        v_c = v + np.cross(w, r)
        Jx, Jq = model.jacobians(pose)
        qdot = motor_rates(Jx, Jq, twist)
        kinetic = 0.5 * m * v_c @ v_c + 0.5 * w @ (R @ Ic_body @ R.T) @ w
        return kinetic + 0.5 * carriages @ qdot**2 - m * gravity @ (pose.position + r)

    pose, twist, rate = motion.at(0.0)
    tau = model.inverse_dynamics(
        pose, twist, rate, inertia, gravity=gravity, external=external, carriage_mass=carriages
    )
    Jx, Jq = model.jacobians(pose)
    qdot = motor_rates(Jx, Jq, twist)
    p_ext = external[:3] @ twist[3:] + external[3:] @ twist[:3]
    scale = np.abs(tau).max() * np.abs(qdot).max() + abs(p_ext) + 1.0
    assert tau @ qdot + p_ext == pytest.approx(_stencil(energy, 1e-3), abs=1e-7 * scale)


# -- CasADi, batches, TOPP coefficients ------------------------------------------------------------


@pytest.mark.parametrize(
    ("model", "make"), [(TT, tt_pose), (GS, gs_pose), (RPS, rps_pose)], ids=["tt", "gs", "rps"]
)
def test_numeric_equals_casadi(model, make):
    rng = np.random.default_rng(5)
    inertia = random_inertia(rng)
    carriages = rng.uniform(0.0, 2.0, model.n_motors)
    p, R = ca.SX.sym("p", 3), ca.SX.sym("R", 3, 3)
    xi, rate = ca.SX.sym("xi", 6), ca.SX.sym("rate", 6)
    tau = model.inverse_dynamics(Pose(p, R), xi, rate, inertia, carriage_mass=carriages)
    fn = ca.Function("id", [p, R, xi, rate], [tau])
    for _ in range(4):
        pose = make(rng)
        twist, twist_rate = rng.normal(size=6), rng.normal(size=6)
        num = model.inverse_dynamics(pose, twist, twist_rate, inertia, carriage_mass=carriages)
        sym = np.asarray(fn(pose.position, pose.rotation, twist, twist_rate)).reshape(-1)
        np.testing.assert_allclose(sym, num, rtol=0, atol=1e-12 * max(1.0, np.abs(num).max()))


@pytest.mark.parametrize(
    ("model", "make"), [(TT, tt_pose), (GS, gs_pose), (RPS, rps_pose)], ids=["tt", "gs", "rps"]
)
def test_batched_equals_one_by_one(model, make):
    rng = np.random.default_rng(9)
    inertia = random_inertia(rng)
    poses = [make(rng) for _ in range(3)]
    batch = Pose(np.stack([p.position for p in poses]), np.stack([p.rotation for p in poses]))
    X, A = rng.normal(size=(3, 6)), rng.normal(size=(3, 6))
    res = motion_forces(model, batch, X, A, inertia, carriage_mass=0.7)
    for k, pose in enumerate(poses):
        one = motion_forces(model, pose, X[k], A[k], inertia, carriage_mass=0.7)
        np.testing.assert_allclose(res.motor[k], one.motor, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(res.limb[k], one.limb, rtol=1e-12, atol=1e-12)


@given(seeds)
def test_path_force_coefficients_reassemble_the_inverse_dynamics(seed):
    rng = np.random.default_rng(seed)
    pose = tt_pose(rng)
    inertia = random_inertia(rng)
    xs, xs2 = rng.normal(size=6), rng.normal(size=6)
    sdot, sddot = rng.uniform(-2, 2), rng.uniform(-5, 5)
    ext = rng.normal(size=6)
    k = path_force_coefficients(TT, pose, xs, xs2, inertia, external=ext, carriage_mass=0.8)
    direct = TT.inverse_dynamics(
        pose, xs * sdot, xs * sddot + xs2 * sdot**2, inertia, external=ext, carriage_mass=0.8
    )
    np.testing.assert_allclose(k.a * sddot + k.b * sdot**2 + k.c, direct, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize(
    ("model", "make"), [(TT, tt_pose), (GS, gs_pose), (RPS, rps_pose)], ids=["tt", "gs", "rps"]
)
def test_acceleration_force_map_is_the_slope_in_the_twist_rate(model, make):
    """``tau(xi, xi_dot) - tau(xi, 0) = K xi_dot`` (the controller's linear rows), and the
    spatial inertia is the part of the Newton-Euler wrench linear in the twist rate."""
    rng = np.random.default_rng(21)
    inertia = random_inertia(rng)
    masses = rng.uniform(0.0, 2.0, model.n_motors)
    poses = [make(rng) for _ in range(3)]
    batch = Pose(np.stack([p.position for p in poses]), np.stack([p.rotation for p in poses]))
    K_batch = acceleration_force_map(model, batch, inertia, carriage_mass=masses)
    for k, pose in enumerate(poses):
        xi, rate = rng.normal(size=6), rng.normal(size=6)
        K = acceleration_force_map(model, pose, inertia, carriage_mass=masses)
        full = model.inverse_dynamics(pose, xi, rate, inertia, carriage_mass=masses)
        rest = model.inverse_dynamics(pose, xi, np.zeros(6), inertia, carriage_mass=masses)
        np.testing.assert_allclose(full - rest, K @ rate, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(K_batch[k], K, rtol=1e-12, atol=1e-12)
        M = spatial_inertia(pose, inertia)
        zero_g = platform_wrench(pose, np.zeros(6), rate, inertia, gravity=(0, 0, 0))
        np.testing.assert_allclose(M @ rate, zero_g, rtol=1e-12, atol=1e-12)
    p, R = ca.SX.sym("p", 3), ca.SX.sym("R", 3, 3)
    fn = ca.Function("K", [p, R], [acceleration_force_map(model, Pose(p, R), inertia, masses)])
    sym = np.asarray(fn(poses[0].position, poses[0].rotation))
    np.testing.assert_allclose(sym, K_batch[0], rtol=0, atol=1e-12 * np.abs(K_batch[0]).max())


def test_bad_arguments_are_named():
    pose = Pose(np.array([0.0, 0.0, 0.17]), np.eye(3))
    body = PlatformInertia.point_mass(1.0)
    z = np.zeros(6)
    with pytest.raises(InvalidInputError, match="inertia"):
        TT.inverse_dynamics(pose, z, z, 3.0)
    with pytest.raises(InvalidInputError, match="twist_rate"):
        TT.inverse_dynamics(pose, z, np.zeros(5), body)
    with pytest.raises(InvalidInputError, match="gravity"):
        TT.inverse_dynamics(pose, z, z, body, gravity=(0, -9.81))
    with pytest.raises(InvalidInputError, match="carriage_mass"):
        TT.inverse_dynamics(pose, z, z, body, carriage_mass=[1.0, 2.0])
    with pytest.raises(InvalidInputError, match="carriage_mass"):
        TT.inverse_dynamics(pose, z, z, body, carriage_mass=-1.0)
