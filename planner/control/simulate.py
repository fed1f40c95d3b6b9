"""Closed-loop simulation of a resolved-rate controller driving a parallel manipulator.

Each tick ``k`` (period ``dt = controller.dt``):

1. the platform pose is measured, optionally with Gaussian noise (``noise`` std, m on the
   position and rad on a left rotation increment ``exp([n]x) R``); the motor positions are
   measured exactly (encoders);
2. the controller returns the command ``u_k`` for the reference at ``t_k`` (a fixed target, or
   ``trajectory.pose_at(t_k)`` with ``trajectory.twist_at(t_k)`` as feedforward; after the
   trajectory ends its last pose is held);
3. the motors follow the command held for one tick, exactly (``q += dt u``) or through a
   first-order lag ``tau v' = u - v`` integrated exactly for the zero-order hold,

   .. math::  \\alpha = e^{-dt/\\tau},
              \\quad q_{k+1} = q_k + dt\\,u_k + \\tau(1-\\alpha)(v_k - u_k),
              \\quad v_{k+1} = u_k + \\alpha (v_k - u_k);

4. the platform follows through ``model.forward_kinematics(q_{k+1}, guess=pose_k)``, which
   keeps the assembly mode of the previous pose.

The result holds the true trajectories, tracking errors, margins, active-limit counts, tick
times and every hard-limit or margin violation found (with ``tol = 1e-9``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any, Protocol, runtime_checkable

import numpy as np

from screwkin.errors import ScrewkinError
from screwkin.manipulators.base import BatchEvaluation, LowerMobility, ParallelManipulator
from screwkin.pose import Pose, exp_so3, log_so3

from ..errors import InvalidStateError
from ..limits import LimitSet, PlatformSpeed
from ..limits.force import ForceLimit
from ..sizes import check_simulation

__all__ = ["Reference", "SimulationResult", "command_sample", "simulate"]


class TickController(Protocol):
    """What :func:`simulate` needs of a controller (a
    :class:`~planner.control.rrc.ResolvedRateController`, or a wrapper that records its ticks)."""

    dt: float
    limit_set: LimitSet

    def step(self, q: Any, pose: Pose, target: Pose, feedforward: Any = None) -> np.ndarray:
        """One tick: the motor velocity command, ``(n,)``."""
        ...

    @property
    def last_status(self) -> str | None:
        """The status of the last tick."""
        ...

    @property
    def last_n_active(self) -> int:
        """Active constraints of the last tick."""
        ...

    @property
    def last_iterations(self) -> int:
        """Solver iterations of the last tick."""
        ...


@runtime_checkable
class Reference(Protocol):
    """A reference motion: a trajectory (:class:`~planner.trajectory.Trajectory` has it)."""

    duration: float

    def pose_at(self, t: Any) -> Pose:
        """The pose at time(s) ``t``, s."""
        ...

    def twist_at(self, t: Any) -> Any:
        """The twist ``[omega; v_P]`` at time(s) ``t``, ``(..., 6)``."""
        ...


#: Relative excess below which a limit counts as held (:meth:`planner.limits.Limit.excess`).
VIOLATION_TOLERANCE = 1e-9
#: The same for the motor forces: the controller's force rows are exact in the twist rate and
#: linearise the velocity products about the last command's twist, so the realised force may
#: exceed the row by the velocity products of one tick's twist change (second order in it).
FORCE_TOLERANCE = 1e-6


@dataclass(frozen=True)
class SimulationResult:
    """Outcome of :func:`simulate` over ``N`` ticks (fewer if the run stopped early).

    Attributes
    ----------
    times
        ``(N + 1,)`` s.
    q
        True motor positions ``(N + 1, n)``, m.
    qdot
        Commands ``(N, n)``, m/s (held over ``[t_k, t_k+1)``).
    motor_velocity
        True motor velocities ``(N + 1, n)`` (equal to the commands without lag).
    positions, rotations
        True platform poses, ``(N + 1, 3)`` m and ``(N + 1, 3, 3)``.
    position_error, orientation_error
        Distance ``|p_ref - p|`` (m) and angle ``|log(R_ref R^T)|`` (rad) to the reference at
        each time, ``(N + 1,)``.
    margins
        True ``[inverse_margins; forward_margin]`` at each pose, ``(N + 1, n_limbs + 1)``.
    active_counts
        Number of active hard constraints per tick, ``(N,)``.
    statuses
        Ticks per controller status (``"solved"``, ``"relaxed"``, ``"fallback"``).
    tick_times
        Wall time of each ``controller.step`` call, ``(N,)`` s.
    iterations
        Solver iterations of each tick, ``(N,)``; :attr:`deadline` summarises both.
    period
        The control period ``dt``, s.
    violations
        Descriptions of every hard limit (travel, velocity, acceleration, foot limits) and
        margin broken by the true motion, beyond ``1e-9``; empty when all held.
    failure
        Why the run stopped early (e.g. forward kinematics failed), else ``None``.
    """

    times: np.ndarray
    q: np.ndarray
    qdot: np.ndarray
    motor_velocity: np.ndarray
    positions: np.ndarray
    rotations: np.ndarray
    position_error: np.ndarray
    orientation_error: np.ndarray
    margins: np.ndarray
    active_counts: np.ndarray
    statuses: dict[str, int]
    tick_times: np.ndarray
    violations: list[str]
    failure: str | None
    iterations: np.ndarray | None = None
    period: float = 0.0

    @property
    def deadline(self) -> dict[str, float]:
        """Deadline statistics of the ticks: tick time median, p99, p99.9 and max (s), solver
        iterations median and max (-1 where the solver did not count), and the number of
        ticks that took longer than the control period."""
        t = self.tick_times
        its = self.iterations if self.iterations is not None else np.full(len(t), -1)
        if not len(t):
            return {}
        return {
            "tick_median": float(np.median(t)),
            "tick_p99": float(np.percentile(t, 99)),
            "tick_p99_9": float(np.percentile(t, 99.9)),
            "tick_max": float(np.max(t)),
            "iterations_median": float(np.median(its)),
            "iterations_max": int(np.max(its)),
            "ticks_over_period": int(np.sum(t > self.period)) if self.period > 0 else 0,
        }

    @property
    def poses(self) -> Pose:
        """The true platform poses as a batched :class:`~screwkin.pose.Pose`."""
        return Pose(self.positions, self.rotations)

    @property
    def completed(self) -> bool:
        """True when every tick ran."""
        return self.failure is None


def _twists(model: ParallelManipulator, P: np.ndarray, R: np.ndarray, V: np.ndarray) -> np.ndarray:
    """The platform twist ``[omega; v_P]`` of the motor velocities ``V`` at each pose,
    ``xdot = [J_x; J_c]^{-1} [J_q v; 0]`` (the constraint rows for a lower-mobility model)."""
    out = np.zeros((len(P), 6))
    swap = [3, 4, 5, 0, 1, 2]
    for k in range(len(P)):
        pose = Pose(P[k], R[k])
        Jx, Jq = (np.asarray(a, dtype=float) for a in model.jacobians(pose))
        rhs = Jq @ V[k]
        if isinstance(model, LowerMobility) and Jx.shape[0] < 6:
            Jc = np.asarray(model.constraint_wrenches(pose), dtype=float)[:, swap]
            Jx, rhs = np.vstack([Jx, Jc]), np.concatenate([rhs, np.zeros(len(Jc))])
        out[k] = np.linalg.solve(Jx, rhs)
    return out


def command_sample(
    model: ParallelManipulator,
    Q: np.ndarray,
    U: np.ndarray,
    P: np.ndarray,
    R: np.ndarray,
    margins: np.ndarray,
    dt: float,
    twists: bool = False,
) -> SimpleNamespace:
    """The closed-loop run as a sample the limits' checkers read, one entry per tick.

    Positions and margins at the ticks, the commands ``u_k`` as ``qdot`` (the last held) and
    their change ``(u_k - u_{k-1}) / dt`` from rest as ``qddot``; with ``twists`` also the twist
    ``M u_k`` of the command at each pose (:func:`_twists`) and its rate
    ``(xi_k - xi_{k-1}) / dt`` from rest (what the controller's force rows bound).
    """
    n = Q.shape[1]
    qdot = np.vstack([U, U[-1:]]) if len(U) else np.zeros_like(Q)
    qddot = np.diff(np.vstack([np.zeros((1, n)), qdot]), axis=0) / dt
    sample = SimpleNamespace(
        times=np.arange(len(Q)) * dt,
        poses=Pose(P, R),
        q=Q,
        qdot=qdot,
        qddot=qddot,
        inverse_margins=margins[:, :-1],
        forward_margin=margins[:, -1],
    )
    if twists:
        sample.twists = _twists(model, P, R, qdot)
        sample.twist_rates = np.diff(np.vstack([np.zeros((1, 6)), sample.twists]), axis=0) / dt
    return sample


def _violations(
    model: ParallelManipulator,
    controller: TickController,
    Q: np.ndarray,
    U: np.ndarray,
    P: np.ndarray,
    R: np.ndarray,
    margins: np.ndarray,
    dt: float,
) -> list[str]:
    """The hard limits the closed-loop run broke, one line per label, worst excess first.

    Positions, commands and margins are judged at the ticks; the acceleration is that of the
    command, ``(u_k - u_{k-1}) / dt`` from rest (the controller's bound is ``|u_k - u_{k-1}|
    <= a dt``); the platform speed (when limited) that of the twist ``M u_k`` of the command at
    each pose (what the controller bounds); the motor forces (when limited) the inverse
    dynamics at each pose of that twist and its rate ``(xi_k - xi_{k-1}) / dt`` from rest
    (:func:`command_sample`), within :data:`FORCE_TOLERANCE`. Other relative excesses within
    :data:`VIOLATION_TOLERANCE` (scaled to each limit's normalisation) count as held.
    """
    limits = controller.limit_set
    forces = [i for i in limits if isinstance(i, ForceLimit)]
    twists = limits.get(PlatformSpeed) is not None or bool(forces)
    sample = command_sample(model, Q, U, P, R, margins, dt, twists)
    force_labels = {lab for i in forces for lab in i.labels(model)}
    out = []
    for lab, excess in limits.excess(sample).items():
        worst = float(np.max(excess, initial=-np.inf))
        if worst > (FORCE_TOLERANCE if lab in force_labels else VIOLATION_TOLERANCE):
            k = int(np.argmax(excess))
            out.append((worst, f"{lab} exceeded by {100 * worst:.3g}% at t = {k * dt:.4g} s"))
    return [text for _, text in sorted(out, reverse=True)]


def _noise_std(noise: Any) -> tuple[float, float]:
    if noise is None:
        return 0.0, 0.0
    arr = np.broadcast_to(np.asarray(noise, dtype=float), (2,))
    if not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise InvalidStateError("noise", f"must be >= 0 (m, rad), got {noise!r}")
    return float(arr[0]), float(arr[1])


def simulate(
    model: ParallelManipulator,
    controller: TickController,
    trajectory_or_target: Pose | Reference,
    duration: float | None = None,
    q0: Any = None,
    pose0: Pose | None = None,
    motor_lag: float | None = None,
    noise: Any = None,
    seed: int = 0,
) -> SimulationResult:
    """Run ``controller`` in closed loop on ``model`` (see the module docstring).

    Parameters
    ----------
    model
        The robot (a :class:`~screwkin.manipulators.base.ParallelManipulator`; its
        ``evaluate_batch`` when it is a :class:`~screwkin.manipulators.base.BatchEvaluation`).
    controller
        A :class:`~planner.control.rrc.ResolvedRateController` (its status and active count
        are read from ``last_status`` / ``last_n_active`` each tick, no report is built).
    trajectory_or_target
        A fixed target :class:`~screwkin.pose.Pose`, or a trajectory (anything with
        ``duration``, ``pose_at(t)`` and ``twist_at(t)``).
    duration
        Simulated time, s; default the trajectory's duration (required for a fixed target).
    q0, pose0
        Start motors and pose. With only ``pose0``, ``q0`` is its inverse kinematics; with both,
        the platform starts at ``forward_kinematics(q0, pose0)``; a trajectory's first pose is
        the default ``pose0``.
    motor_lag
        First-order time constant of the motors, s (``None`` or 0: ideal motors).
    noise
        Std of the pose measurement: one number for both, or ``(metres, radians)``.
    seed
        Seed of the noise generator.

    Raises
    ------
    InvalidStateError
        On a missing duration or start pose, or a bad ``motor_lag`` / ``noise``.
    """
    dt = float(controller.dt)
    fixed: Pose | None = None
    reference: Reference | None = None
    if isinstance(trajectory_or_target, Pose):
        fixed = trajectory_or_target
    elif isinstance(trajectory_or_target, Reference):
        reference = trajectory_or_target
    else:
        raise InvalidStateError(
            "trajectory_or_target", "expected a Pose or a trajectory (duration, pose_at, twist_at)"
        )
    if duration is None:
        if reference is None:
            raise InvalidStateError("duration", "a fixed target needs a duration (s)")
        duration = float(reference.duration)
    if not (math.isfinite(duration) and duration > 0):
        raise InvalidStateError("duration", f"must be positive, got {duration!r}")
    check_simulation(duration, dt)
    if pose0 is None:
        if reference is None:
            raise InvalidStateError("pose0", "a fixed target needs a start pose")
        pose0 = reference.pose_at(0.0)
    lag = 0.0 if motor_lag is None else float(motor_lag)
    if not (math.isfinite(lag) and lag >= 0):
        raise InvalidStateError("motor_lag", f"must be >= 0 s, got {motor_lag!r}")
    sig_p, sig_r = _noise_std(noise)
    rng = np.random.default_rng(seed)

    n_ticks = math.ceil(duration / dt - 1e-9)
    noise_draws = rng.standard_normal((n_ticks, 6)) if (sig_p > 0 or sig_r > 0) else None
    times = np.arange(n_ticks + 1) * dt
    # References, sampled once (batched calls are much cheaper than one per tick).
    if reference is None:
        assert fixed is not None
        ref_p = np.broadcast_to(fixed.position, (n_ticks + 1, 3))
        ref_R = np.broadcast_to(fixed.rotation, (n_ticks + 1, 3, 3))
        ref_tw = np.zeros((n_ticks + 1, 6))
    else:
        T = float(reference.duration)
        tt = np.minimum(times, T)
        ref = reference.pose_at(tt)
        ref_p, ref_R = np.asarray(ref.position), np.asarray(ref.rotation)
        ref_tw = np.array(reference.twist_at(tt), dtype=np.float64)
        ref_tw[times > T] = 0.0

    if q0 is None:
        q = np.array(model.inverse_kinematics(pose0), dtype=float)
        pose = pose0
    else:
        q = np.array(q0, dtype=float).reshape(-1)
        pose = model.forward_kinematics(q, pose0)
    n = q.shape[0]
    alpha = math.exp(-dt / lag) if lag > 0 else 0.0

    Q = np.empty((n_ticks + 1, n))
    V = np.empty((n_ticks + 1, n))
    U = np.empty((n_ticks, n))
    P = np.empty((n_ticks + 1, 3))
    R = np.empty((n_ticks + 1, 3, 3))
    active = np.zeros(n_ticks, dtype=np.int64)
    tick = np.zeros(n_ticks)
    iters = np.full(n_ticks, -1, dtype=np.int64)
    statuses: dict[str, int] = {}
    v = np.zeros(n)
    Q[0], V[0], P[0], R[0] = q, v, pose.position, pose.rotation
    failure = None
    k_done = 0
    for k in range(n_ticks):
        meas = pose
        if noise_draws is not None:
            e = noise_draws[k]
            meas = Pose(pose.position + sig_p * e[:3], exp_so3(sig_r * e[3:]) @ pose.rotation)
        target = fixed if fixed is not None else Pose(ref_p[k], ref_R[k])
        t0 = time.perf_counter()
        u = controller.step(q, meas, target, None if reference is None else ref_tw[k])
        tick[k] = time.perf_counter() - t0
        status, active[k] = controller.last_status or "", controller.last_n_active
        iters[k] = controller.last_iterations
        statuses[status] = statuses.get(status, 0) + 1
        if lag > 0:
            q = q + dt * u + lag * (1 - alpha) * (v - u)
            v = u + alpha * (v - u)
        else:
            q = q + dt * u
            v = u
        U[k] = u
        try:
            pose = model.forward_kinematics(q, pose)
        except ScrewkinError as exc:
            failure = f"forward kinematics failed at t = {times[k + 1]:.4f} s: {exc}"
            Q[k + 1], V[k + 1] = q, v
            break
        Q[k + 1], V[k + 1], P[k + 1], R[k + 1] = q, v, pose.position, pose.rotation
        k_done = k + 1
    N = k_done
    Q, V, U, P, R = Q[: N + 1], V[: N + 1], U[:N], P[: N + 1], R[: N + 1]
    margins = np.empty((N + 1, int(model.n_limbs) + 1))
    batch = model.evaluate_batch(P, R) if isinstance(model, BatchEvaluation) else None
    if batch is not None and bool(np.all(batch.reachable)):
        margins[:, :-1] = batch.inverse_margins
        margins[:, -1] = batch.forward_margin
    else:
        for k in range(N + 1):
            st = model.evaluate(Pose(P[k], R[k]))
            margins[k, :-1] = st.inverse_margins
            margins[k, -1] = st.forward_margin
    pos_err = np.linalg.norm(ref_p[: N + 1] - P, axis=1)
    rot_err = np.linalg.norm(log_so3(ref_R[: N + 1] @ np.swapaxes(R, -1, -2)), axis=1)

    violations = _violations(model, controller, Q, U, P, R, margins, dt)
    return SimulationResult(
        times=times[: N + 1],
        q=Q,
        qdot=U,
        motor_velocity=V,
        positions=P,
        rotations=R,
        position_error=pos_err,
        orientation_error=rot_err,
        margins=margins,
        active_counts=active[:N],
        statuses=statuses,
        tick_times=tick[:N],
        violations=violations,
        failure=failure,
        iterations=iters[:N],
        period=dt,
    )
