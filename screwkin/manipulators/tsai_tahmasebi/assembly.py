"""Forward kinematics of the Tsai-Tahmasebi robot: the assembly from motor coordinates.

:func:`solve_assembly` is the reference path of :meth:`TsaiTahmasebi.forward_kinematics`
(trust-region Newton on the loop closures from a guess, then the check that the assembly has the
model's IK branches); :func:`all_assemblies` the multi-start search of
:meth:`TsaiTahmasebi.forward_kinematics_all`. The methods document both.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from ... import backend as bk
from ...errors import ForwardKinematicsError, InvalidInputError, UnreachablePoseError
from ...pose import Pose, log_so3
from .._checks import check_pose, check_solver_settings, check_starts
from .._trust_region import CONVERGED, failure_reason
from . import _compiled
from .geometry import branch_gap_tolerance

if TYPE_CHECKING:
    from .model import TsaiTahmasebi

__all__ = ["all_assemblies", "branches_of", "check_branches", "numeric_motors", "solve_assembly"]


def numeric_motors(q: Any) -> np.ndarray:
    """Motor coordinates ``(..., 6)`` as a float array; symbolic input is refused (forward
    kinematics is numeric)."""
    q = bk.as_vector(q, 6, "q")
    if bk.is_symbolic(q):
        raise InvalidInputError("q", "forward kinematics is numeric; pass a float array")
    return np.asarray(q)


def solve_assembly(
    model: TsaiTahmasebi, q: Any, guess: Pose, tolerance: float, max_iterations: int
) -> Pose:
    """The assembly with motor coordinates ``q`` (``(6,)`` or ``(N, 6)``, m) reached from
    ``guess`` by the reference (numpy) trust-region Newton iteration; errors as
    :meth:`TsaiTahmasebi.forward_kinematics`."""

    q = numeric_motors(q)
    guess = check_pose(guess)
    if guess.is_symbolic or guess.batch_shape != q.shape[:-1] or q.ndim > 2:
        raise InvalidInputError(
            "guess",
            f"expected a numeric Pose with batch shape {q.shape[:-1]} to match q "
            f"(q may be (6,) or (N, 6))",
        )
    model.loop_closure.check_assembly_possible(q)
    single = q.ndim == 1
    qb = q.reshape(-1, 6)
    res = model.loop_closure.solve(
        qb,
        guess.position.reshape(-1, 3),
        guess.rotation.reshape(-1, 3, 3),
        tolerance=tolerance,
        max_iterations=max_iterations,
    )
    if not np.all(res.converged):
        k = int(np.argmin(res.converged))
        at = "" if single else f" for problem {k} of the batch"
        reason = failure_reason(
            int(res.status[k]),
            float(res.residual[k]),
            float(res.scale[k]),
            tolerance,
            at,
            "try another guess or forward_kinematics_all(q)",
        )
        raise ForwardKinematicsError(
            reason,
            residual=float(res.residual[k]),
            iterations=int(res.iterations[k]),
        )
    sol = Pose(res.position, res.rotation)
    check_branches(model, qb, sol, res)
    return sol[0] if single else sol


def check_branches(model: TsaiTahmasebi, q: np.ndarray, sol: Pose, res: Any) -> None:
    """Refuse an assembly ``sol`` of the feet ``q`` ``(N, 6)`` that is not in the model's IK
    branches (its inverse kinematics does not give ``q`` back), naming the branches it has."""
    try:
        q_back = model.inverse_kinematics(sol)
    except UnreachablePoseError as exc:  # an assembly is always reachable; rounding only
        raise ForwardKinematicsError(
            f"the assembly found is at the edge of the workspace ({exc.reason})",
            residual=float(res.residual.max()),
            iterations=int(res.iterations.max()),
        ) from exc
    gap = np.abs(q_back - q).max(axis=-1)
    if np.any(gap > branch_gap_tolerance(model.characteristic_length, np.max(res.residual))):
        k = int(np.argmax(gap))
        branches = branches_of(model, sol[k], q[k])
        raise ForwardKinematicsError(
            f"the assembly reached from the guess has IK branches {branches}, not this "
            f"model's {model.branches}; use model.with_branches({branches}) or a guess in "
            f"this model's assembly mode",
            residual=float(res.residual[k]),
            iterations=int(res.iterations[k]),
        )


def branches_of(model: TsaiTahmasebi, pose: Pose, q: np.ndarray) -> tuple[int, ...]:
    """Branches ``sign((A_i - B_i) . u_hat_i)`` of the feet ``q`` at ``pose``."""
    A = model.loop_closure.feet(q)
    branches = []
    for i in range(3):
        B = pose.apply(model.platform_points[i])
        s6 = pose.rotation @ model.revolute_axes[i]
        u = model.kappa[i] * np.array([-s6[1], s6[0], 0.0])
        branches.append(1 if float(np.dot(A[i] - B, u)) >= 0 else -1)
    return tuple(branches)


def all_assemblies(
    model: TsaiTahmasebi,
    q: Any,
    n_starts: int,
    seed: int,
    any_branch: bool,
    tolerance: float,
    max_iterations: int,
) -> list[Pose]:
    """Every distinct assembly of the motor coordinates ``q`` ``(6,)`` (m) found by the compiled
    iteration from ``n_starts`` random starts and their mirror images; errors and guarantees as
    :meth:`TsaiTahmasebi.forward_kinematics_all`."""
    q = numeric_motors(q)
    if q.ndim != 1:
        raise InvalidInputError("q", f"expected shape (6,), got {q.shape}")
    n = check_starts(n_starts)
    check_solver_settings(tolerance, max_iterations)
    model.loop_closure.check_assembly_possible(q)
    rng = np.random.default_rng(seed)
    quat = rng.normal(size=(n, 4))
    quat /= np.linalg.norm(quat, axis=-1, keepdims=True)
    R0 = np.ascontiguousarray(_quat_to_matrix(quat))
    centre = np.append(q.reshape(3, 2).mean(axis=0), 0.0)
    span = float(model.limb_lengths.max())
    p0 = centre + rng.uniform(-span, span, size=(n, 3))
    qc = np.ascontiguousarray(q, dtype=float)
    mirror = np.array([1.0, 1.0, -1.0])
    found: list[Pose] = []
    for k in range(n):
        status, p, R, _, _, _ = _compiled.forward_kinematics(
            qc, p0[k], R0[k], _compiled.geometry(model), float(tolerance), int(max_iterations)
        )
        if status != CONVERGED:
            continue
        R = _orthonormalise(R)
        for pk, Rk in ((p, R), (mirror * p, mirror[:, None] * R * mirror)):
            if not any(
                np.linalg.norm(pk - f.position) / model.characteristic_length
                + np.linalg.norm(log_so3(f.rotation.T @ Rk))
                < 1e-6
                for f in found
            ):
                candidate = Pose(pk, Rk)
                if any_branch or same_feet(model, candidate, q):
                    found.append(candidate)
    return sorted(found, key=lambda f: -f.position[2])


def same_feet(model: TsaiTahmasebi, pose: Pose, q: np.ndarray) -> bool:
    """Whether this model's IK at ``pose`` gives back the feet ``q`` (to ``1e-8`` m)."""
    try:
        return bool(np.abs(model.inverse_kinematics(pose) - q).max() <= 1e-8)
    except UnreachablePoseError:
        return False


def _quat_to_matrix(qt: np.ndarray) -> np.ndarray:
    w, x, y, z = qt[..., 0], qt[..., 1], qt[..., 2], qt[..., 3]
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def _orthonormalise(R: np.ndarray) -> np.ndarray:
    U, _, Vt = np.linalg.svd(R)
    return U @ Vt
