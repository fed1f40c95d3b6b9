"""Closed-loop soak of the resolved-rate controller toward random reachable targets.

The Tsai-Tahmasebi robot of the issue's pose pair (``START`` holds every limit with a forward
margin of 0.069 over the bound 0.05; the linearised barrier used to let it fall to 0.0023 on
the way to ``GOAL`` and lose forward kinematics) at ``dt = 2 ms`` with velocity 0.6 m/s and
acceleration 6 m/s^2 drives toward a new random reachable target every 0.3 s. A target is
reachable when its margins are above their bounds and its motor positions inside the travel
limits. Each :class:`SoakConfig` adds travel limits, foot speed/acceleration polygons, a
first-order motor lag (modelled by the controller or not) or measurement noise (on the pose,
Gaussian, and on the motor readings, bounded).

What is checked is the true robot: its margins at the true poses of
:func:`planner.control.simulate.simulate` against the bounds, its motor positions against
the travel, the commands against the motor and foot limits, and whether forward kinematics
followed. With motor-reading noise bounded by ``delta`` the controller is given the bounds
raised and the travel shrunk by the cushions of :func:`reading_cushions` (the
guarantee's limit documented in :mod:`planner.control.margin_guard`), and the true robot is
held to the unraised ones. ``tests/test_rrc_margin.py`` runs a few seeds per configuration;
``benchmarks/soak_rrc.py`` the long version.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from planner import MotorLimits, ResolvedRateController, SingularityMargin
from planner.control.simulate import SimulationResult, simulate
from planner.limits import LimitSet
from screwkin import Pose
from screwkin.errors import ScrewkinError
from screwkin.manipulators import TsaiTahmasebi

START = Pose.from_rotvec([-0.0405, -0.0882, 0.0456], np.radians([24.98, 50.13, 33.72]))
GOAL = Pose.from_rotvec([-0.1264, -0.0683, 0.2027], np.radians([13.23, -7.75, -1.74]))
#: Centre of the random targets (8 cm / 0.5 rad around it).
BASE = Pose.from_rotvec([-0.08, -0.08, 0.12], [0.2, 0.3, 0.2])
MARGIN = SingularityMargin(0.2, 0.05)
DT = 0.002
#: Seconds between targets.
PERIOD = 0.3


@dataclass(frozen=True)
class SoakConfig:
    """One soak configuration.

    Parameters
    ----------
    name
        Label.
    travel
        Travel limits: 2 cm beyond the motor positions of ``START``, ``GOAL`` and ``BASE``
        per axis (else +-0.4 m, which never binds).
    foot
        Foot speed 0.5 m/s and foot acceleration 6 m/s^2 (polygons in the controller).
    lag
        Time constant of the motors' first-order lag, s (0: ideal motors).
    lag_modelled
        ``True``: the controller's ``motor_lag`` is ``lag``; ``False``: 0 (not modelled); a
        number: that time constant, s.
    pose_noise
        Std of the measured pose's error, m and rad (Gaussian, :func:`simulate`).
    reading_noise
        Bound of the motor readings' error, m (uniform in ``[-delta, delta]`` per axis).
    """

    name: str
    travel: bool = False
    foot: bool = False
    lag: float = 0.0
    lag_modelled: float | bool = True
    pose_noise: float = 0.0
    reading_noise: float = 0.0


CONFIGS = (
    SoakConfig("plain"),
    SoakConfig("travel", travel=True),
    SoakConfig("foot", foot=True),
    SoakConfig("lag 10 ms", lag=0.01),
    SoakConfig("lag 5 ms modelled as 10 ms", lag=0.005, lag_modelled=0.01),
    SoakConfig("pose noise", pose_noise=1e-4),
    SoakConfig("reading noise", reading_noise=2e-6),
    SoakConfig("all", travel=True, foot=True, lag=0.01, pose_noise=1e-4, reading_noise=2e-6),
)
#: Lags the controller models too short or not at all: outside the guard's guarantee
#: (:mod:`planner.control.margin_guard`); the benchmark reports them.
OUTSIDE = (
    SoakConfig("lag 10 ms unmodelled", lag=0.01, lag_modelled=False),
    SoakConfig("lag 2 ms unmodelled", lag=0.002, lag_modelled=False),
    SoakConfig("lag 15 ms modelled as 10 ms", lag=0.015, lag_modelled=0.01),
)


def robot() -> TsaiTahmasebi:
    return TsaiTahmasebi.symmetric()


def true_limits(model: TsaiTahmasebi, config: SoakConfig) -> MotorLimits:
    """The robot's limits in ``config`` (what the true motion is held to)."""
    lower: Any = -0.4
    upper: Any = 0.4
    if config.travel:
        qs = np.array([model.inverse_kinematics(p) for p in (START, GOAL, BASE)])
        lower, upper = qs.min(axis=0) - 0.02, qs.max(axis=0) + 0.02
    foot = {"foot_speed": 0.5, "foot_acceleration": 6.0} if config.foot else {}
    return MotorLimits(velocity=0.6, acceleration=6.0, lower=lower, upper=upper, **foot)


def reading_cushions(model: TsaiTahmasebi, delta: float) -> tuple[float, float]:
    """``(inverse, forward)`` margin cushions for motor readings in error by at most
    ``delta`` (m): the largest ``|G_s M|_1 delta`` over the poses the soak visits near the
    bounds (sampled), times 2. See :mod:`planner.control.margin_guard`."""
    if delta == 0:
        return 0.0, 0.0
    rng = np.random.default_rng(12345)
    worst = np.zeros(2)
    for pose in (START, *(_near(model, rng) for _ in range(200))):
        st = model.evaluate(pose, gradients=True)
        A = st.margin_gradients @ np.linalg.solve(st.Jx, st.Jq)
        row = np.abs(A).sum(axis=1)
        worst = np.maximum(worst, [row[:-1].max(), row[-1]])
    return 2.0 * delta * float(worst[0]), 2.0 * delta * float(worst[1])


def _near(model: TsaiTahmasebi, rng: np.random.Generator) -> Pose:
    """A pose around ``BASE`` whose smallest margin excess is small (at most 0.05)."""
    while True:
        pose = Pose.from_rotvec(
            BASE.position + rng.uniform(-0.08, 0.08, 3), rng.uniform(-0.5, 0.5, 3)
        )
        try:
            st = model.evaluate(pose)
        except ScrewkinError:
            continue
        excess = min(
            st.forward_margin - MARGIN.forward, np.min(st.inverse_margins) - MARGIN.inverse
        )
        if 0 <= excess <= 0.05:
            return pose


def controller_bounds(
    model: TsaiTahmasebi, config: SoakConfig
) -> tuple[MotorLimits, SingularityMargin]:
    """The limits and margin the controller is given: the true ones, with the reading-noise
    cushions when the motor readings are noisy (travel shrunk by ``delta``)."""
    lim = true_limits(model, config)
    delta = config.reading_noise
    if delta == 0:
        return lim, MARGIN
    c_inv, c_fwd = reading_cushions(model, delta)
    margin = SingularityMargin(MARGIN.inverse + c_inv, MARGIN.forward + c_fwd)
    shrunk = MotorLimits(
        velocity=lim.velocity, acceleration=lim.acceleration,
        lower=np.asarray(lim.lower) + delta, upper=np.asarray(lim.upper) - delta,
        foot_speed=lim.foot_speed, foot_acceleration=lim.foot_acceleration,
    )  # fmt: skip
    return shrunk, margin


def reachable_target(
    model: TsaiTahmasebi,
    rng: np.random.Generator,
    limits: MotorLimits,
    margin: SingularityMargin,
) -> Pose:
    """A pose within 8 cm / 0.5 rad of ``BASE`` with every margin above its bound and the
    motors inside the travel (1 mm in)."""
    lower, upper = np.asarray(limits.lower) + 1e-3, np.asarray(limits.upper) - 1e-3
    for _ in range(2000):
        pose = Pose.from_rotvec(
            BASE.position + rng.uniform(-0.08, 0.08, 3), rng.uniform(-0.5, 0.5, 3)
        )
        try:
            st = model.evaluate(pose)
        except ScrewkinError:
            continue
        q = np.asarray(st.q)
        if (
            st.forward_margin > margin.forward
            and np.all(st.inverse_margins > margin.inverse)
            and np.all(q > lower)
            and np.all(q < upper)
        ):
            return pose
    raise AssertionError("no reachable target found")


class Targets:
    """A reference that jumps to the next pose of ``poses`` every ``period`` seconds."""

    def __init__(self, poses: list[Pose], period: float) -> None:
        self.poses, self.period = poses, period
        self.duration = period * len(poses)
        self._P = np.array([p.position for p in poses])
        self._R = np.array([p.rotation for p in poses])

    def pose_at(self, t: Any) -> Pose:
        k = np.minimum((np.asarray(t, dtype=float) / self.period).astype(int), len(self.poses) - 1)
        return Pose(self._P[k], self._R[k])

    def twist_at(self, t: Any) -> np.ndarray:
        return np.zeros((*np.shape(t), 6))


class NoisyReadings:
    """The controller fed motor readings in error by up to ``delta`` (uniform per axis), held
    by :func:`simulate` to the true limits ``limit_set``; counts the guard's corrections and
    records the CPU time of every ``step`` (ns, :func:`time.process_time_ns`)."""

    def __init__(
        self, ctrl: ResolvedRateController, limit_set: LimitSet, delta: float, seed: int
    ) -> None:
        self.ctrl, self.dt, self.limit_set = ctrl, ctrl.dt, limit_set
        self.delta = delta
        self._rng = np.random.default_rng(seed + 1000)
        self.corrections = 0
        self.cpu_ns: list[int] = []

    def step(self, q: Any, pose: Pose, target: Pose, feedforward: Any = None) -> np.ndarray:
        if self.delta > 0:
            q = q + self._rng.uniform(-self.delta, self.delta, len(q))
        t0 = time.process_time_ns()
        u = self.ctrl.step(q, pose, target, feedforward)
        self.cpu_ns.append(time.process_time_ns() - t0)
        guard = self.ctrl._guard
        self.corrections += guard.corrections if guard is not None else 0
        return u

    @property
    def last_status(self) -> str | None:
        return self.ctrl.last_status

    @property
    def last_n_active(self) -> int:
        return self.ctrl.last_n_active

    @property
    def last_iterations(self) -> int:
        return self.ctrl.last_iterations


@dataclass(frozen=True)
class SoakRun:
    """Outcome of one soak run (see :func:`soak`)."""

    config: str
    seed: int
    ticks: int
    min_excess: float
    fallbacks: int
    corrections: int
    fk_lost: bool
    violations: list[str]
    tick_times: np.ndarray
    cpu_times: np.ndarray
    result: SimulationResult


def soak(
    config: SoakConfig, seed: int, n_targets: int, solver: str = "daqp", model: Any = None
) -> SoakRun:
    """``n_targets`` targets, ``PERIOD`` s each; even seeds start at ``START`` (seed 0 toward
    ``GOAL`` first), odd ones at a random reachable pose.

    ``min_excess`` is the smallest true margin excess over the true bounds (inverse and
    forward) along the run; ``violations`` are :func:`simulate`'s, judged against the true
    limits and margins."""
    model = robot() if model is None else model
    rng = np.random.default_rng(seed)
    lim, margin = controller_bounds(model, config)
    targets = [reachable_target(model, rng, lim, margin) for _ in range(n_targets)]
    if seed == 0:
        targets[0] = GOAL
    start = START if seed % 2 == 0 else reachable_target(model, rng, lim, margin)
    lm = config.lag_modelled
    tau = (config.lag if lm else 0.0) if isinstance(lm, bool) else float(lm)
    ctrl = ResolvedRateController(
        model, lim, margin, DT, solver=solver, motor_lag=tau, warmup=start
    )
    truth = LimitSet.build(model, true_limits(model, config), MARGIN, formulation="control")
    loop = NoisyReadings(ctrl, truth, config.reading_noise, seed)
    noise = (config.pose_noise, config.pose_noise) if config.pose_noise else None
    run = simulate(
        model, loop, Targets(targets, PERIOD), pose0=start, motor_lag=config.lag or None,
        noise=noise, seed=seed,
    )  # fmt: skip
    excess = min(
        float(np.min(run.margins[:, :-1])) - MARGIN.inverse,
        float(np.min(run.margins[:, -1])) - MARGIN.forward,
    )
    return SoakRun(
        config=config.name,
        seed=seed,
        ticks=len(run.qdot),
        min_excess=excess,
        fallbacks=run.statuses.get("fallback", 0),
        corrections=loop.corrections,
        fk_lost=run.failure is not None,
        violations=run.violations,
        tick_times=run.tick_times,
        cpu_times=np.asarray(loop.cpu_ns, dtype=float) * 1e-9,
        result=run,
    )


def ticks_of(n_targets: int) -> int:
    """Ticks of a run of ``n_targets`` targets."""
    return math.ceil(n_targets * PERIOD / DT - 1e-9)
