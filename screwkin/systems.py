"""Screw systems: linear spans of screws, their rank, intersection and reciprocal system.

An ``n``-system is the linear span of ``n`` independent screws (Hunt's *order* ``n``). Its
*reciprocal system* is the set of screws whose reciprocal product (eq. 3) with every screw of the
system vanishes. In the full motion space (``d = 6``) that is the null space of
``B^T Delta`` with ``B`` a basis of the system, a ``(6 - n)``-system, and the reciprocal of the
reciprocal is the system again.

Lower-dimensional motion spaces (section 3 of the reference, ``d = 3``) are described by a
:class:`MotionSpace`: the twists a body can have (planar motion: ``[0, 0, w_z, v_x, v_y, 0]``;
spherical motion about ``c``: rotations ``[w; c x w]``) and the wrenches that do work on them
(planar: ``[f_x, f_y, 0, 0, 0, m_z]``; spherical: couples ``[0; m]``). A system of twists of that
space has a reciprocal ``(d - n)``-system of wrenches of the *dual* space, and back.

Units and tolerances
--------------------
The last three components of a screw carry a length (moment = position x direction), so
"small" is meaningless until a length is fixed. Every system carries a characteristic length
``L`` (metres): numerical work is done on *scaled* screws ``[w; v / L]``, which leaves the
reciprocity condition unchanged (``(S a)^T Delta (S b) = a^T Delta b / L`` with
``S = diag(I, I / L)``). By default ``L`` is the largest ``|v| / |w|`` of the given finite-pitch
screws (the distance of the farthest axis from the origin plus its pitch), or 1 m if every axis
passes through the origin. Each scaled screw is normalised to unit length before its span is
taken, so the rank does not depend on intensities either: a singular value of the stack below
``tol`` times the largest counts as zero (``tol`` defaults to :data:`DEFAULT_TOL`).

The :attr:`ScrewSystem.basis` columns are orthonormal in the scaled coordinates
(``(S B)^T (S B) = I``), which keeps them well conditioned whatever the unit of length.
ScrewSystem is numeric (it uses the SVD); symbolic reciprocal screws of limbs are in
:mod:`screwkin.limb`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .backend import is_symbolic
from .errors import InvalidInputError
from .screw import DELTA

__all__ = ["DEFAULT_TOL", "MotionSpace", "ScrewSystem", "characteristic_length"]

#: Relative tolerance on singular values (rank) and on residuals (:meth:`ScrewSystem.contains`).
DEFAULT_TOL = 1e-8

_TINY = 1e-300


def characteristic_length(screws: np.ndarray) -> float:
    """Largest ``|v| / |w|`` over the finite-pitch rows of ``screws`` (metres), or 1.0.

    Rows with ``|w| <= 1e-12 |v|`` (infinite pitch) carry no length and are skipped.
    """
    s = np.asarray(screws, dtype=float).reshape(-1, 6)
    wn = np.linalg.norm(s[:, :3], axis=1)
    vn = np.linalg.norm(s[:, 3:], axis=1)
    finite = wn > 1e-12 * np.maximum(vn, _TINY)
    if not np.any(finite):
        return 1.0
    L = float(np.max(vn[finite] / wn[finite]))
    return L if L > 1e-12 else 1.0


def _scale(L: float) -> np.ndarray:
    return np.concatenate([np.ones(3), np.full(3, 1.0 / L)])


def _screws_arg(s: Any) -> np.ndarray:
    """Screw argument ``s`` as a finite float array of shape ``(..., 6)``."""
    try:
        x = np.asarray(s, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError("s", "expected screws of shape (..., 6) of numbers") from exc
    if x.shape[-1:] != (6,) or not np.all(np.isfinite(x)):
        raise InvalidInputError("s", f"expected finite screws of shape (..., 6), got {x.shape}")
    return x


def _orthonormal_span(M: np.ndarray, tol: float) -> np.ndarray:
    """Orthonormal basis (columns) of the span of the columns of ``M`` (6 x k), by SVD."""
    if M.shape[1] == 0:
        return np.zeros((M.shape[0], 0))
    norms = np.linalg.norm(M, axis=0)
    keep = norms > _TINY
    if not np.any(keep):
        return np.zeros((M.shape[0], 0))
    M = M[:, keep] / norms[keep]
    U, sv, _ = np.linalg.svd(M, full_matrices=False)
    r = int(np.sum(sv > tol * sv[0]))
    return U[:, :r]


def _null_space(M: np.ndarray, tol: float) -> np.ndarray:
    """Orthonormal basis (columns) of the null space of ``M`` (m x n), by SVD."""
    n = M.shape[1]
    if M.shape[0] == 0:
        return np.eye(n)
    _, sv, Vt = np.linalg.svd(M, full_matrices=True)
    scale = max(sv[0], 1.0) if sv.size else 1.0
    r = int(np.sum(sv > tol * scale))
    return Vt[r:].T


@dataclass(frozen=True, eq=False)
class MotionSpace:
    """A space of twists of dimension ``d`` and the space of wrenches that act on it.

    Use the constructors :meth:`spatial`, :meth:`planar` and :meth:`spherical`.

    Attributes
    ----------
    name
        ``"spatial"``, ``"planar"``, ``"spherical"`` (twists) or the same with ``"-wrench"``.
    twists
        ``(6, d)`` basis of the screws that belong to this space.
    duals
        ``(6, d)`` basis of the space in which reciprocal screws are sought; ``duals^T Delta
        twists`` is invertible, so the pairing is non-degenerate.
    """

    name: str
    twists: np.ndarray = field(repr=False)
    duals: np.ndarray = field(repr=False)

    @property
    def dimension(self) -> int:
        """``d``: 6 for spatial motion, 3 for planar and spherical motion."""
        return self.twists.shape[1]

    @classmethod
    def spatial(cls) -> MotionSpace:
        """Full spatial motion, ``d = 6`` (its own dual)."""
        return cls("spatial", np.eye(6), np.eye(6))

    @classmethod
    def planar(cls) -> MotionSpace:
        """Planar motion in the x-y plane: twists ``[0, 0, w_z, v_x, v_y, 0]``, ``d = 3``.

        The dual wrenches are the in-plane forces and the normal moment
        ``[f_x, f_y, 0, 0, 0, m_z]``.
        """
        E = np.eye(6)
        return cls("planar", E[:, [2, 3, 4]], E[:, [5, 0, 1]])

    @classmethod
    def spherical(cls, center: Any = (0.0, 0.0, 0.0)) -> MotionSpace:
        """Spherical motion about ``center`` (metres): twists ``[w; c x w]``, ``d = 3``.

        The dual wrenches are the couples ``[0; m]``.
        """
        c = np.asarray(center, dtype=float)
        if c.shape != (3,) or not np.all(np.isfinite(c)):
            raise InvalidInputError("center", f"expected a finite 3-vector, got {center!r}")
        E = np.eye(3)
        twists = np.vstack([E, np.cross(c[None, :], E).T])
        duals = np.vstack([np.zeros((3, 3)), E])
        return cls("spherical", twists, duals)

    def dual(self) -> MotionSpace:
        """The space with the roles of twists and wrenches exchanged."""
        if self.name == "spatial":
            return self
        if self.name.endswith("-wrench"):
            name = self.name.removesuffix("-wrench")
        else:
            name = f"{self.name}-wrench"
        return MotionSpace(name, self.duals, self.twists)

    def same_as(self, other: MotionSpace, tol: float = 1e-12) -> bool:
        """True if both describe the same pair of subspaces."""
        return (
            self.dimension == other.dimension
            and _same_span(self.twists, other.twists, tol)
            and _same_span(self.duals, other.duals, tol)
        )


def _same_span(A: np.ndarray, B: np.ndarray, tol: float) -> bool:
    Qa = _orthonormal_span(A, 1e-12)
    Qb = _orthonormal_span(B, 1e-12)
    if Qa.shape[1] != Qb.shape[1]:
        return False
    return bool(np.linalg.norm(Qa @ Qa.T - Qb @ Qb.T) <= max(tol, 1e-10))


class ScrewSystem:
    """The linear span of a set of screws (an ``n``-system) in a motion space.

    Parameters
    ----------
    screws
        ``(k, 6)`` array-like whose rows are screws, or a list of 6-vectors (intensities do not
        matter; ``k = 0`` gives the 0-system).
    tol
        Relative tolerance for the rank and for :meth:`contains`; :data:`DEFAULT_TOL` if None.
    space
        The motion space the screws belong to (default :meth:`MotionSpace.spatial`).
    length
        Characteristic length ``L`` in metres used to scale moments (see the module docstring);
        inferred with :func:`characteristic_length` when None.

    Attributes
    ----------
    rank
        Order ``n`` of the system.
    basis
        ``(6, n)`` basis, orthonormal in the scaled coordinates ``[w; v / L]``.

    Raises
    ------
    InvalidInputError
        On wrong shapes, NaN or infinite entries, CasADi symbols, a non-positive ``tol`` or
        ``length``, or screws that do not belong to ``space``.

    Examples
    --------
    >>> import numpy as np
    >>> R = ScrewSystem([[0, 0, 1, 0, 0, 0]])      # a revolute joint on the z axis
    >>> R.reciprocal().rank
    5
    """

    def __init__(
        self,
        screws: Any,
        tol: float | None = None,
        *,
        space: MotionSpace | None = None,
        length: float | None = None,
    ) -> None:
        if is_symbolic(screws) or (
            isinstance(screws, list | tuple) and any(is_symbolic(s) for s in screws)
        ):
            raise InvalidInputError(
                "screws",
                "ScrewSystem is numeric (it uses an SVD); for symbolic reciprocal screws use "
                "screwkin.limb.Limb or screwkin.limb.reciprocal_screw",
            )
        try:
            S = np.asarray(screws, dtype=float)
        except (TypeError, ValueError) as exc:
            raise InvalidInputError("screws", f"expected a (k, 6) array of numbers: {exc}") from exc
        if S.size == 0:
            S = np.zeros((0, 6))
        if S.ndim == 1 and S.shape == (6,):
            S = S[None, :]
        if S.ndim != 2 or S.shape[1] != 6:
            raise InvalidInputError(
                "screws", f"expected a (k, 6) array (rows are screws), got shape {S.shape}"
            )
        if not np.all(np.isfinite(S)):
            raise InvalidInputError("screws", "contains NaN or infinite entries")
        tol = DEFAULT_TOL if tol is None else float(tol)
        if not (tol > 0 and np.isfinite(tol)):
            raise InvalidInputError("tol", f"must be a positive number, got {tol}")
        L = characteristic_length(S) if length is None else float(length)
        if not (L > 0 and np.isfinite(L)):
            raise InvalidInputError("length", f"must be a positive length in metres, got {length}")
        self.tol = tol
        self.length = L
        self.space = MotionSpace.spatial() if space is None else space
        scale = _scale(L)
        Q = _orthonormal_span((S * scale).T, tol)
        self._scaled = Q
        self.basis = Q / scale[:, None]
        if self.space.dimension < 6 and Q.shape[1] > 0:
            Es = _orthonormal_span(self.space.twists * scale[:, None], 1e-12)
            resid = Q - Es @ (Es.T @ Q)
            if np.linalg.norm(resid) > 1e3 * tol:
                raise InvalidInputError(
                    "screws",
                    f"not all screws belong to the {self.space.name} motion space; give screws of "
                    "that space or use the default spatial space",
                )

    @classmethod
    def _from_scaled(
        cls, Q: np.ndarray, tol: float, space: MotionSpace, length: float
    ) -> ScrewSystem:
        obj = cls.__new__(cls)
        obj.tol, obj.length, obj.space = tol, length, space
        obj._scaled = Q
        obj.basis = Q / _scale(length)[:, None]
        return obj

    # -- basic properties -------------------------------------------------------------------

    @property
    def rank(self) -> int:
        """Order ``n`` of the system (number of independent screws)."""
        return self._scaled.shape[1]

    @property
    def dimension(self) -> int:
        """Dimension ``d`` of the motion space (6, or 3 for planar / spherical)."""
        return self.space.dimension

    @property
    def screws(self) -> np.ndarray:
        """The basis as rows, ``(n, 6)`` (the same screws as :attr:`basis`)."""
        return self.basis.T.copy()

    def __len__(self) -> int:
        return self.rank

    def __repr__(self) -> str:
        return f"ScrewSystem(rank={self.rank}, space={self.space.name}, length={self.length:.3g})"

    # -- membership ---------------------------------------------------------------------------

    def residual(self, s: Any) -> np.ndarray:
        """Relative distance of screw(s) ``s`` from the system, in scaled coordinates.

        ``|P_perp S s| / |S s|`` with ``S`` the scaling of the system; ``(...,)`` for
        ``(..., 6)`` input. Zero screws have residual 0.
        """
        xs = _screws_arg(s) * _scale(self.length)
        Q = self._scaled
        r = xs - (xs @ Q) @ Q.T
        n = np.linalg.norm(xs, axis=-1)
        return np.linalg.norm(r, axis=-1) / np.maximum(n, _TINY)

    def contains(self, s: Any, tol: float | None = None) -> bool:
        """True if the screw ``s`` (6,) -- or every row of a ``(k, 6)`` array -- is in the span.

        The test is ``residual(s) <= tol`` (relative, scaled; default: the system's ``tol``
        times 100, to absorb rounding in how ``s`` was built).
        """
        tol = 100 * self.tol if tol is None else tol
        return bool(np.all(self.residual(s) <= tol))

    def contains_system(self, other: ScrewSystem, tol: float | None = None) -> bool:
        """True if every screw of ``other`` belongs to this system."""
        if other.rank == 0:
            return True
        return self.contains(other.basis.T, tol)

    def same_as(self, other: ScrewSystem, tol: float | None = None) -> bool:
        """True if both systems span the same screws (and live in the same motion space)."""
        return (
            self.rank == other.rank
            and self.space.same_as(other.space)
            and self.contains_system(other, tol)
            and other.contains_system(self, tol)
        )

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, ScrewSystem):
            return NotImplemented
        return self.same_as(other)

    __hash__ = None  # type: ignore[assignment]

    # -- operations ---------------------------------------------------------------------------

    def _common(self, other: ScrewSystem) -> tuple[float, float]:
        if not isinstance(other, ScrewSystem):
            raise InvalidInputError("other", f"expected a ScrewSystem, got {type(other).__name__}")
        if not self.space.same_as(other.space):
            raise InvalidInputError(
                "other",
                f"systems live in different motion spaces ({self.space.name} and "
                f"{other.space.name}); combine systems of one space",
            )
        return max(self.length, other.length), max(self.tol, other.tol)

    def _rescaled(self, L: float) -> np.ndarray:
        """Orthonormal scaled basis of this system in the scaling of length ``L``."""
        return _orthonormal_span(self.basis * _scale(L)[:, None], self.tol)

    def span(self, other: ScrewSystem) -> ScrewSystem:
        """The smallest system containing both (the sum of the two subspaces)."""
        L, tol = self._common(other)
        M = np.hstack([self._rescaled(L), other._rescaled(L)])
        return ScrewSystem._from_scaled(_orthonormal_span(M, tol), tol, self.space, L)

    def intersection(self, other: ScrewSystem) -> ScrewSystem:
        """The screws common to both systems.

        Computed as the null space of the stacked orthogonal complements
        ``[I - Q_a Q_a^T; I - Q_b Q_b^T]`` (scaled coordinates).
        """
        L, tol = self._common(other)
        Qa, Qb = self._rescaled(L), other._rescaled(L)
        n = Qa.shape[0]
        M = np.vstack([np.eye(n) - Qa @ Qa.T, np.eye(n) - Qb @ Qb.T])
        N = _null_space(M, np.sqrt(tol))
        return ScrewSystem._from_scaled(N, tol, self.space, L)

    def reciprocal(self) -> ScrewSystem:
        """The reciprocal ``(d - n)``-system: every screw ``r`` of the dual space with
        ``r^T Delta s = 0`` for all ``s`` in this system.

        Numerically the null space (by SVD) of ``(S B)^T Delta (S F)``, with ``B`` the basis,
        ``F`` a basis of the dual space and ``S`` the moment scaling; then orthonormalised.
        """
        scale = _scale(self.length)
        F = _orthonormal_span(self.space.duals * scale[:, None], 1e-12)
        M = self._scaled.T @ DELTA @ F
        Y = _null_space(M, self.tol) if self.rank else np.eye(F.shape[1])
        Q = _orthonormal_span(F @ Y, self.tol)
        return ScrewSystem._from_scaled(Q, self.tol, self.space.dual(), self.length)

    def is_reciprocal_to(self, s: Any, tol: float | None = None) -> bool:
        """True if the screw ``s`` is reciprocal to every screw of this system.

        The reciprocal products with the scaled basis, divided by ``|S s|``, must be below
        ``tol`` (default 100 times the system's ``tol``). ``s`` may be ``(6,)`` or ``(k, 6)``
        rows (then every row must be reciprocal).

        Raises
        ------
        InvalidInputError
            If ``s`` is not finite screws of shape ``(..., 6)``.
        """
        tol = 100 * self.tol if tol is None else tol
        x = _screws_arg(s)
        xs = x * _scale(self.length)
        prod = xs @ DELTA @ self._scaled
        n = np.linalg.norm(xs, axis=-1, keepdims=True)
        return bool(np.all(np.abs(prod) <= tol * np.maximum(n, _TINY)))
