"""One IPOPT solve of the knot NLP and the trajectory through its knots.

:func:`solve_nlp` runs the cached NLP of a grid (:mod:`planner.trajopt.transcription`) from an
initial point (and multipliers, for a warm start) under the row and variable bounds of
:func:`planner.trajopt.refine.bounds`; :func:`knot_trajectory` turns its solution into the
:class:`~planner.trajectory.result.KnotTrajectory` through the knots (the quintic Hermite
segments of the knots' pose, twist and twist rate). Both the planner's starts
(:mod:`planner.trajopt.outcome`) and the bounded replan (:mod:`planner.trajopt.bounded`) solve
through them.
"""

from __future__ import annotations

import numpy as np

from screwkin.manipulators.base import LowerMobility
from screwkin.pose import Pose, exp_so3

from ..trajectory.result import KnotTrajectory
from .model_rows import project_to_manifold
from .problem import PlanOptions, TrajectoryProblem
from .transcription import NLPSolution, Transcription

__all__ = [
    "INFEASIBLE",
    "JERK_REFERENCE_ACCELERATION",
    "SUCCESS",
    "NLPBounds",
    "converged",
    "knot_trajectory",
    "nlp_parameters",
    "solve_nlp",
]

#: IPOPT statuses of a solution.
SUCCESS = ("Solve_Succeeded", "Solved_To_Acceptable_Level")

#: IPOPT statuses that show (locally) that the knot problem has no feasible point.
INFEASIBLE = ("Infeasible_Problem_Detected",)

#: Motor acceleration (m/s^2) up to which ``options.jerk_regularisation`` weighs the platform
#: jerk as given; above it the weight falls as ``JERK_REFERENCE_ACCELERATION / max_j a_j``, so
#: the smoothing term (which grows with the square of the accelerations used) does not outweigh
#: the duration on fast motors. Measured (plan over the TOPP-timed line, or over the collocation
#: reference of ``benchmarks/collocation_reference.py``): README move at 60 m/s^2 6.7 % with the
#: plain weight, 0.7 % with the scaled one; the bend scenario at 6 m/s^2 2.3 % -> 0.8 %.
JERK_REFERENCE_ACCELERATION = 0.6

#: ``(lbx, ubx, lbg, ubg)`` of one solve (:func:`planner.trajopt.refine.bounds`).
NLPBounds = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def converged(sol: NLPSolution) -> bool:
    """Whether IPOPT ended at a (possibly acceptable) solution."""
    return sol.success or sol.status in SUCCESS


def nlp_parameters(
    tr: Transcription, problem: TrajectoryProblem, fractions: np.ndarray, options: PlanOptions
) -> np.ndarray:
    """The NLP parameters: ``R_ref``, grid fractions, weights and acceleration scales."""
    a_max = float(np.max(problem.limits.acceleration))
    jerk = options.jerk_regularisation * min(1.0, JERK_REFERENCE_ACCELERATION / a_max)
    w = np.array([*problem.weights, jerk], dtype=float)
    if w[1] == 0 and w[2] == 0:
        w[1] = options.regularisation
    return np.concatenate(
        [
            problem.poses[0].rotation.reshape(-1, order="F"),
            fractions,
            w,
            problem.limits.acceleration,
        ]
    )


def solve_nlp(
    tr: Transcription,
    problem: TrajectoryProblem,
    fractions: np.ndarray,
    x0: np.ndarray,
    lam: tuple[np.ndarray, np.ndarray] | None,
    options: PlanOptions,
    nlp_bounds: NLPBounds,
) -> NLPSolution:
    """IPOPT on ``tr`` from ``x0`` (clipped to the variable bounds), warm-started from the
    multipliers ``lam = (lam_x, lam_g)`` when given, with ``options.ipopt`` on top of the
    transcription's settings."""
    p = nlp_parameters(tr, problem, fractions, options)
    lbx, ubx = nlp_bounds[0], nlp_bounds[1]
    x0 = np.clip(x0, lbx, ubx)
    extra = tuple(sorted(options.ipopt.items()))
    if lam is None:
        return tr.solve(x0, p, nlp_bounds, ipopt=extra)
    return tr.solve(x0, p, nlp_bounds, lam[0], lam[1], ipopt=extra)


def knot_trajectory(
    tr: Transcription, problem: TrajectoryProblem, fractions: np.ndarray, sol: NLPSolution
) -> KnotTrajectory:
    """The trajectory through the knots of ``sol``: rotations re-orthonormalised, the fixed
    poses (start, waypoints, goal) pinned exactly, a lower-mobility robot's knots projected
    onto its motion manifold (:func:`planner.trajopt.model_rows.project_to_manifold`)."""
    states, durations, _ = tr.unpack(sol.x)
    st = tr.structure
    h = durations[st.interval_phase()] * fractions
    times = np.concatenate([[0.0], np.cumsum(h)])
    R = exp_so3(states[:, 3:6]) @ problem.poses[0].rotation
    # Re-orthonormalise (IPOPT's iterate is exact to rounding) and pin the fixed poses exactly.
    U, _, Vt = np.linalg.svd(R)
    R = U @ Vt
    p = states[:, 0:3].copy()
    twists, rates = states[:, 6:12].copy(), states[:, 12:18].copy()
    fixed = np.zeros(st.n_knots, dtype=bool)
    for j, k in enumerate(st.phase_knots):
        p[k] = problem.poses[j].position
        R[k] = problem.poses[j].rotation
        fixed[k] = True
    poses = Pose(p, R)
    if isinstance(problem.model, LowerMobility):
        poses, twists, rates = project_to_manifold(problem.model, poses, twists, rates, fixed)
    return KnotTrajectory(problem.model, times, poses, twists, rates, evaluator=tr.sampler)
