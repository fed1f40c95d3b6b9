"""One limb of a parallel manipulator: an open chain of one-dof joints and its Jacobian rows.

Section 3 of the reference. The platform twist is a combination of the limb's ``l`` unit joint
screws, ``xdot = sum_j qdot_j $_j`` (eq. 5). For each actuated joint ``j`` we choose a screw
``$_r,j`` reciprocal to *every other* joint of the limb (the unactuated ones and the other
actuated ones) but not to ``$_j``; the reciprocal product of eq. (5) with it leaves

.. math:: \\$_{r,j}^T \\dot x = (\\$_{r,j}^T \\$_j)\\, \\dot q_j ,

so ``J_x,i`` has the rows ``(Delta $_r,j)^T`` and ``J_q,i`` is diagonal (eq. 6). Screws not
reciprocal to ``$_j`` but reciprocal to all the others exist exactly when ``$_j`` is not in the
span of the other joints.

Choice and normalisation of the reciprocal screw
------------------------------------------------
* Six-joint limbs: the other five screws have a unique reciprocal screw (a 1-system). It is the
  *generalised cross product* of the five rows of ``M = [$_k^T Delta]``: the 6-vector whose
  ``k``-th entry is ``(-1)^k det(M without column k)`` (:func:`cofactor_vector`). The numeric path
  takes it from an SVD, the symbolic path from this closed form; a test checks they agree.
* Fewer joints (``l < 6``): the screws reciprocal to the others form a ``(7 - l)``-system. The
  numeric path takes the one that maximises ``$_r^T $_j`` per unit scaled norm (the projection of
  ``S^-1 Delta $_j`` on the system, with ``S = diag(I, I/L)`` the moment scaling of
  :mod:`screwkin.systems`) and then, when that screw has a non-zero pitch and a zero-pitch
  alternative ``$_r + t c`` exists along a constraint wrench ``c``, takes the line with the smallest
  ``|t|`` (``prefer_lines=True``; lines are the paper's choice and have the nicest geometry).
  The symbolic path uses the projection in closed form, ``S^-1 (I - M^T (M M^T)^-1 M) S^-1 Delta
  $_j`` with ``M = A_o Delta S^-1``, without the line preference; it agrees with the numeric path
  whenever the projection already is a line (e.g. limbs whose other joints form an R-S, P-S or
  U-S chain) or ``prefer_lines=False``.
* Every reciprocal screw is scaled to unit intensity (:func:`screwkin.screw.intensity`:
  ``|s_r| = 1``, or ``|m_r| = 1`` for an infinite-pitch screw, with the threshold
  :data:`screwkin.screw.DIRECTION_EPS`) with the sign that makes ``$_r^T $_j > 0``, so ``J_q,i``
  has a positive diagonal (the paper's eq. 12 allows either sign; flip a row of both matrices to
  compare).
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

from .backend import is_symbolic
from .errors import InvalidInputError, NoReciprocalScrewError, RankDeficientError
from .screw import intensity, reciprocal_product, swap_halves
from .systems import DEFAULT_TOL, ScrewSystem, _scale, characteristic_length

__all__ = ["Limb", "cofactor_vector", "normalise_reciprocal"]


def cofactor_vector(M: Any) -> Any:
    """Generalised cross product of the five rows of ``M`` (5 x 6): ``M x = 0``.

    ``x_k = (-1)^k det(M with column k removed)`` (``k = 0..5``); ``x`` is non-zero exactly when
    the rows are independent. Numpy ``(5, 6)`` -> ``(6,)``; CasADi ``5 x 6`` -> ``6 x 1``.
    """
    if is_symbolic(M):
        if M.shape != (5, 6):
            raise InvalidInputError("M", f"expected a 5 x 6 matrix, got {M.shape}")
        cols = list(range(6))
        entries = [(-1) ** k * ca.det(M[:, [c for c in cols if c != k]]) for k in range(6)]
        return ca.vertcat(*entries)
    M = np.asarray(M, dtype=float)
    if M.shape != (5, 6):
        raise InvalidInputError("M", f"expected a (5, 6) matrix, got {M.shape}")
    minors = np.stack([np.delete(M, k, axis=1) for k in range(6)])
    return np.array([(-1) ** k for k in range(6)]) * np.linalg.det(minors)


def normalise_reciprocal(r: Any, s_j: Any) -> Any:
    """Scale ``r`` to unit intensity with ``r^T Delta s_j > 0`` (see the module docstring).

    Intensity is :func:`screwkin.screw.intensity`: ``|r[:3]|``, or ``|r[3:]|`` at infinite pitch
    (``|r[:3]| <= DIRECTION_EPS * max(1, |r[3:]|)``), so ``intensity`` of the result is 1. The
    CasADi version uses ``if_else`` and ``sign`` (it yields a zero row when
    ``r^T Delta s_j = 0``).
    """
    p = reciprocal_product(r, s_j)
    if is_symbolic(r, s_j):
        return r * ca.sign(p) / intensity(r)
    r = np.asarray(r, dtype=float)
    return r * (np.sign(p) / intensity(r))


def _as_rows(screws: Any) -> tuple[Any, bool]:
    """Validate joint screws: numpy ``(l, 6)`` or CasADi ``l x 6``."""
    if isinstance(screws, ca.SX | ca.MX):
        if screws.shape[1] != 6:
            if screws.shape == (6, 1):
                return screws.T, True
            raise InvalidInputError(
                "screws", f"expected an l x 6 CasADi matrix (rows are screws), got {screws.shape}"
            )
        return screws, True
    if isinstance(screws, list | tuple) and any(is_symbolic(s) for s in screws):
        rows = []
        for k, s in enumerate(screws):
            if is_symbolic(s):
                if s.shape not in ((6, 1), (1, 6)):
                    raise InvalidInputError(f"screws[{k}]", f"expected a 6-vector, got {s.shape}")
                rows.append(s.T if s.shape == (6, 1) else s)
            else:
                a = np.asarray(s, dtype=float).reshape(-1)
                if a.shape != (6,) or not np.all(np.isfinite(a)):
                    raise InvalidInputError(f"screws[{k}]", "expected a finite 6-vector")
                rows.append(ca.DM(a).T)
        return ca.vertcat(*rows), True
    if isinstance(screws, ca.DM):
        screws = screws.full()
    try:
        S = np.asarray(screws, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError("screws", f"expected an (l, 6) array of numbers: {exc}") from exc
    if S.ndim != 2 or S.shape[1] != 6:
        raise InvalidInputError(
            "screws", f"expected an (l, 6) array whose rows are joint screws, got {S.shape}"
        )
    if not np.all(np.isfinite(S)):
        raise InvalidInputError("screws", "contains NaN or infinite entries")
    zero = np.linalg.norm(S, axis=1) < 1e-12
    if np.any(zero):
        raise InvalidInputError(
            "screws", f"joint screw(s) {np.flatnonzero(zero).tolist()} are zero; give unit screws"
        )
    return S, False


class Limb:
    """An open chain of one-dof joints (base to platform) with its actuated subset.

    Parameters
    ----------
    screws
        Unit joint screws, base to platform, as rows: ``(l, 6)`` array-like with ``1 <= l <= 6``,
        a CasADi ``l x 6`` matrix, or a list of 6-vectors (numeric or CasADi). All about the
        same reference point as the platform twist (usually the platform's point P).
    actuated
        Indices (0-based, in ``screws``) of the actuated joints, ``g >= 1`` distinct indices.
    tol
        Relative rank tolerance for the numeric path (default :data:`screwkin.systems.DEFAULT_TOL`).
    length
        Characteristic length (m) that scales moments; numeric default
        :func:`screwkin.systems.characteristic_length` of the screws, symbolic default 1 m. It
        only affects the choice of reciprocal screw when ``l < 6``.
    prefer_lines
        Numeric ``l < 6`` only: prefer a zero-pitch reciprocal screw (see the module docstring).

    Raises
    ------
    InvalidInputError
        Wrong shapes, NaN, zero screws, more than six joints, bad actuated indices, a ``tol``
        that is not a positive finite number, a non-positive ``length``.
    """

    def __init__(
        self,
        screws: Any,
        actuated: Any,
        *,
        tol: float | None = None,
        length: float | None = None,
        prefer_lines: bool = True,
    ) -> None:
        S, symbolic = _as_rows(screws)
        l = S.shape[0]
        if not 1 <= l <= 6:
            raise InvalidInputError(
                "screws",
                f"a limb has 1 to 6 one-dof joints, got {l}; a redundant limb (l > 6) has no "
                "screw reciprocal to all joints but one",
            )
        try:
            act = tuple(int(a) for a in np.atleast_1d(np.asarray(actuated)))
        except (TypeError, ValueError) as exc:
            raise InvalidInputError(
                "actuated", f"expected joint indices, got {actuated!r}"
            ) from exc
        if len(act) == 0:
            raise InvalidInputError("actuated", "a limb needs at least one actuated joint")
        if len(set(act)) != len(act):
            raise InvalidInputError("actuated", f"repeated joint indices in {act}")
        bad = [a for a in act if not 0 <= a < l]
        if bad:
            raise InvalidInputError(
                "actuated", f"indices {bad} out of range for a limb of {l} joints (0..{l - 1})"
            )
        self.screws = S
        self.actuated = act
        self.is_symbolic = symbolic
        try:
            tol = DEFAULT_TOL if tol is None else float(tol)
        except (TypeError, ValueError) as exc:
            raise InvalidInputError("tol", f"must be a positive number, got {tol!r}") from exc
        if not (tol > 0 and np.isfinite(tol)):
            raise InvalidInputError("tol", f"must be a positive number, got {tol!r}")
        self.tol = tol
        if length is None:
            length = 1.0 if symbolic else characteristic_length(S)
        length = float(length)
        if not (length > 0 and np.isfinite(length)):
            raise InvalidInputError("length", f"must be a positive length in metres, got {length}")
        self.length = length
        self.prefer_lines = bool(prefer_lines)

    # -- structure ------------------------------------------------------------------------------

    @property
    def n_joints(self) -> int:
        """Number ``l`` of one-dof joints."""
        return self.screws.shape[0]

    @property
    def unactuated(self) -> tuple[int, ...]:
        """Indices of the unactuated joints."""
        return tuple(k for k in range(self.n_joints) if k not in self.actuated)

    def _numeric(self, what: str) -> None:
        if self.is_symbolic:
            raise InvalidInputError("screws", f"{what} needs numeric joint screws (it uses an SVD)")

    def screw_system(self) -> ScrewSystem:
        """The limb's ``l``-system of joint twists (numeric)."""
        self._numeric("screw_system")
        return ScrewSystem(self.screws, self.tol, length=self.length)

    @property
    def rank(self) -> int:
        """Rank of the joint screws (``l`` for a limb in a regular configuration)."""
        return self.screw_system().rank

    def unactuated_reciprocal(self) -> ScrewSystem:
        """The ``(6 - k)``-system reciprocal to the ``k`` unactuated joints (section 3)."""
        self._numeric("unactuated_reciprocal")
        rows = self.screws[list(self.unactuated)]
        return ScrewSystem(rows, self.tol, length=self.length).reciprocal()

    # -- reciprocal screws ---------------------------------------------------------------------

    def _others(self, j: int) -> Any:
        idx = [k for k in range(self.n_joints) if k != j]
        if self.is_symbolic:
            return ca.vertcat(*[self.screws[k, :] for k in idx]) if idx else ca.SX(0, 6)
        return self.screws[idx]

    def _check_rank(self) -> None:
        """Raise the specific error of a rank-deficient limb (numeric)."""
        l = self.n_joints
        rank = self.rank
        if rank == l:
            return
        for j in self.actuated:
            others = ScrewSystem(self._others(j), self.tol, length=self.length)
            if others.rank == rank:
                raise NoReciprocalScrewError(
                    j,
                    f"actuated joint {j} lies in the span of the limb's other joints (rank {rank} "
                    f"of {l} joints): no screw is reciprocal to all of them but not to joint {j}. "
                    "The limb is at an inverse (actuator) singularity, or another joint should be "
                    "actuated.",
                )
        raise RankDeficientError(
            "the unactuated joints of the limb are linearly dependent (a passive self-motion), "
            "so the reciprocal screws are not determined; move the limb out of this "
            "configuration or remove the redundant joint",
            rank,
            l,
        )

    def _numeric_reciprocal(self, j: int) -> np.ndarray:
        s_j = self.screws[j]
        L = self.length
        scale = _scale(L)
        R = ScrewSystem(self._others(j), self.tol, length=L).reciprocal()
        Q = R.basis * scale[:, None]
        g = swap_halves(s_j) / scale
        r = (Q @ (Q.T @ g)) / scale
        if self.n_joints < 6 and self.prefer_lines:
            r = self._prefer_line(r)
        return normalise_reciprocal(r, s_j)

    def _prefer_line(self, r: np.ndarray) -> np.ndarray:
        """Move ``r`` along a constraint wrench to a zero-pitch screw, if one exists.

        Works in scaled coordinates ``[w; v / L]``: the pitch numerator of ``r + t c`` is the
        quadratic ``(w + t c_w)·(v + t c_v) / L``; the real root of smallest ``|t|`` is taken.
        """
        L = self.length
        w, v = r[:3], r[3:] / L
        size = w @ w + v @ v
        if abs(w @ v) <= 1e-10 * size:
            return r
        best = None
        for c in self.constraint_wrenches():
            cw, cv = c[:3], c[3:] / L
            k = np.sqrt((cw @ cw + cv @ cv) / size)
            cw, cv = cw / k, cv / k
            a, b, q2 = w @ v, w @ cv + cw @ v, cw @ cv
            if abs(q2) > 1e-12 * size:
                roots = np.roots([q2, b, a])
            elif abs(b) > 1e-12 * size:
                roots = np.array([-a / b])
            else:
                continue
            for t in roots:
                real = abs(t.imag) <= 1e-9 * abs(t) and np.linalg.norm(w + t.real * cw) > 1e-6
                if real and (best is None or abs(t.real) < abs(best[0])):
                    best = (t.real, np.concatenate([cw, cv * L]))
        if best is None:
            return r
        return r + best[0] * best[1]

    def _symbolic_reciprocal(self, j: int) -> Any:
        s_j = self.screws[j, :].T
        A = self._others(j)
        if self.n_joints == 6:
            r = cofactor_vector(swap_halves(A))
        else:
            sinv = ca.DM(1.0 / _scale(self.length))
            g = sinv * swap_halves(s_j)
            if A.shape[0] == 0:
                rp = g
            else:
                M = ca.mtimes(swap_halves(A), ca.diag(sinv))
                rp = g - ca.mtimes(M.T, ca.solve(ca.mtimes(M, M.T), ca.mtimes(M, g)))
            r = sinv * rp
        return normalise_reciprocal(r, s_j)

    def reciprocal_screws(self) -> Any:
        """One screw per actuated joint, reciprocal to every other joint of the limb.

        Returns
        -------
        numpy.ndarray or casadi.SX
            ``(g, 6)`` rows ``$_r,j`` in the order of :attr:`actuated`, unit intensity, with
            ``$_r,j^T $_j > 0`` (see the module docstring).

        Raises
        ------
        NoReciprocalScrewError
            If an actuated joint lies in the span of the others (numeric).
        RankDeficientError
            If the unactuated joints are dependent among themselves (numeric).
        """
        if self.is_symbolic:
            return ca.horzcat(*[self._symbolic_reciprocal(j) for j in self.actuated]).T
        self._check_rank()
        return np.stack([self._numeric_reciprocal(j) for j in self.actuated])

    def constraint_wrenches(self) -> Any:
        """Screws reciprocal to every joint: a basis of the ``(6 - rank)``-system, ``(c, 6)``.

        Rows have unit intensity; empty ``(0, 6)`` for a regular six-joint limb. Numeric via
        the SVD (orthonormal in scaled coordinates before normalising); symbolic for
        ``l = 6`` (empty) and ``l = 5`` (the cofactor vector of the five joints).
        """
        if self.is_symbolic:
            if self.n_joints == 6:
                return ca.SX(0, 6)
            if self.n_joints == 5:
                c = cofactor_vector(swap_halves(self.screws))
                return (c / intensity(c)).T
            raise InvalidInputError(
                "screws",
                f"symbolic constraint wrenches have a closed form for 5 or 6 joints only, "
                f"this limb has {self.n_joints}; evaluate the limb numerically",
            )
        B = self.screw_system().reciprocal().basis.T
        return (B / intensity(B)[..., None]).reshape(-1, 6)

    def jacobian_rows(self) -> tuple[Any, Any]:
        """``(J_x,i, J_q,i)`` of eq. (6): ``J_x,i xdot = J_q,i qdot_i``.

        Returns
        -------
        Jx
            ``(g, 6)``: the reciprocal screws with halves swapped, so ``Jx @ xdot =
            $_r^T xdot`` for ``xdot = [omega; v]`` about the screws' reference point.
        Jq
            ``(g, g)`` diagonal with entries ``$_r,j^T $_j > 0``.
        """
        R = self.reciprocal_screws()
        Jx = swap_halves(R)
        if self.is_symbolic:
            d = [
                reciprocal_product(R[i, :], self.screws[j, :]) for i, j in enumerate(self.actuated)
            ]
            return Jx, ca.diag(ca.vertcat(*d))
        return Jx, np.diag(reciprocal_product(R, self.screws[list(self.actuated)]))

    def __repr__(self) -> str:
        kind = "symbolic" if self.is_symbolic else "numeric"
        return f"Limb({self.n_joints} joints, actuated={self.actuated}, {kind})"
