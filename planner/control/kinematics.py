"""The model contract of the controller and its packed kinematic state per tick.

The controller needs, at every measured pose, the packed vector of
:class:`planner.control.layout.KinLayout`: the square velocity system ``J_x xdot = J_q u``
(``6 x 6`` and ``6 x n``), the margins and their gradients. :class:`KinematicsReader` gets it
from the model in one of two ways, chosen once at construction by the model's capabilities:

* a :class:`~screwkin.manipulators.base.PackedState` model: its own ``state_vector(pose,
  True)`` (one compiled call, no result objects; a lower-mobility model's already holds the
  square system below);
* any other :class:`~screwkin.manipulators.base.ParallelManipulator`: ``evaluate(pose,
  gradients=True)`` packed here; for a :class:`~screwkin.manipulators.base.LowerMobility` model
  the ``n_motors x 6`` actuation rows ``J_x`` are completed by the constraint rows ``J_c`` (the
  wrench ``[f; m]`` acts on the twist ``[omega; v_P]`` as the row ``[m; f]``, and every feasible
  twist has ``J_c xdot = 0``), so ``[J_x; J_c] xdot = [J_q u; 0]``.

A model whose ``state_vector`` is a compiled kernel can also be evaluated from compiled code:
:func:`kernel_of` names the kernel (:data:`KERNEL_TSAI_TAHMASEBI`: the Tsai-Tahmasebi model's
``evaluate_pose``) and its packed geometry, and :func:`packed_state` runs it on position and
rotation arrays, with no :class:`~screwkin.pose.Pose` to build (the fused tick of
:mod:`planner.control._fused` evaluates the measured and the predicted pose so).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numba import njit

from screwkin.manipulators.base import LowerMobility, PackedState, ParallelManipulator
from screwkin.manipulators.tsai_tahmasebi import TsaiTahmasebi
from screwkin.manipulators.tsai_tahmasebi import _compiled as _tt
from screwkin.pose import Pose

from ..errors import InvalidArgumentError
from .layout import KinLayout

__all__ = [
    "KERNEL_NONE",
    "KERNEL_TSAI_TAHMASEBI",
    "KinematicsReader",
    "check_model",
    "kernel_of",
    "packed_state",
]

#: :func:`packed_state` kernels: none (the model is evaluated from Python only) ...
KERNEL_NONE = -1
#: ... and the Tsai-Tahmasebi model's compiled ``evaluate_pose``.
KERNEL_TSAI_TAHMASEBI = 0

#: Twist coordinates of a wrench ``[f; m]``'s reciprocal row ``[m; f]``.
WRENCH_TO_ROW = np.array([3, 4, 5, 0, 1, 2])


def check_model(model: Any) -> None:
    """The model contract: a ParallelManipulator with six velocity rows in all (six motors, or
    ``n_motors`` plus ``6 - n_dof`` constraint wrenches).

    Raises
    ------
    InvalidArgumentError
        Naming the model and what it lacks.
    """
    if not isinstance(model, ParallelManipulator):
        raise InvalidArgumentError(
            "model",
            f"expected a robot model (screwkin.manipulators.base.ParallelManipulator), got "
            f"{type(model).__name__}",
        )
    n = int(model.n_motors)
    rows = n + (6 - int(model.n_dof) if isinstance(model, LowerMobility) else 0)
    if rows != 6:
        raise InvalidArgumentError(
            "model",
            f"{type(model).__name__} has {n} motors and {rows - n} constraint wrenches; the "
            "controller maps motor rates to twists through a square 6 x 6 system and needs six "
            "of them together",
        )


def kernel_of(model: ParallelManipulator) -> tuple[int, np.ndarray]:
    """``(kernel, geometry)``: the :func:`packed_state` kernel that computes exactly what
    ``model.state_vector(pose, True)`` returns, and its packed geometry; ``(KERNEL_NONE,
    empty)`` for a model without one (or whose class overrides ``state_vector``)."""
    if (
        isinstance(model, TsaiTahmasebi)
        and type(model).state_vector is TsaiTahmasebi.state_vector
        and not isinstance(model, LowerMobility)
    ):
        return KERNEL_TSAI_TAHMASEBI, _tt.geometry(model)
    return KERNEL_NONE, np.zeros(0)


@njit(cache=True, error_model="numpy")
def packed_state(kernel, p, R, g, kin):  # pragma: no cover - compiled
    """The packed state at the pose ``(p (3,), R (3, 3))`` into ``kin``
    (:class:`~planner.control.layout.KinLayout`) by the compiled ``kernel`` of
    :func:`kernel_of` with geometry ``g``; False (``kin`` untouched) when the pose is
    unreachable or there is no kernel. The model's ``state_vector`` gives the same numbers
    (and the error that names why a pose is unreachable)."""
    if kernel == KERNEL_TSAI_TAHMASEBI:
        limb, _, _, _, out = _tt.evaluate_pose(p, R, g, True)
        if limb >= 0 or out.shape[0] != kin.shape[0]:
            return False
        for i in range(out.shape[0]):
            kin[i] = out[i]
        return True
    return False


class KinematicsReader:
    """``reader(pose) -> kin``: the packed kinematic state of one pose (module docstring).

    Attributes
    ----------
    layout
        The :class:`~planner.control.layout.KinLayout` of the vector.
    packed
        The model's ``state_vector`` when the packed path is used, else ``None``.
    kernel, geometry
        The compiled kernel of the packed state (:func:`kernel_of`; ``KERNEL_NONE`` if none).
    """

    def __init__(self, model: ParallelManipulator) -> None:
        check_model(model)
        self.model = model
        self.n = int(model.n_motors)
        self.layout = KinLayout(self.n, int(model.n_limbs) + 1)
        self._size = self.layout.size
        self._kin = np.zeros(self._size)
        self.packed: Callable[[Pose, bool], np.ndarray] | None = None
        if isinstance(model, PackedState):
            self.packed = model.state_vector
        #: The :func:`packed_state` kernel of the model and its geometry (:func:`kernel_of`).
        self.kernel, self.geometry = kernel_of(model)

    @property
    def buffer(self) -> np.ndarray:
        """The vector :meth:`__call__` packs into (also the placeholder of a failed tick)."""
        return self._kin

    def __call__(self, pose: Pose) -> np.ndarray:
        """The packed state at ``pose``.

        Raises
        ------
        screwkin.errors.ScrewkinError
            From the model (unreachable pose, ...).
        ValueError
            When the model returns shapes that do not fit the layout.
        """
        if self.packed is not None:
            kin = self.packed(pose, True)
            if type(kin) is not np.ndarray or kin.shape != (self._size,):
                raise ValueError(
                    f"state_vector returned shape {np.shape(kin)}, need ({self._size},)"
                )
            return kin
        self._pack(pose)
        return self._kin

    def _pack(self, pose: Pose) -> None:
        st = self.model.evaluate(pose, gradients=True)
        kin = self._kin
        kin[: self.n] = st.q
        Jx, Jq, margins, G = self.layout.views(kin)
        k = np.shape(st.Jx)[0]
        Jx[:k] = st.Jx
        Jq[:k] = st.Jq
        if k < 6:
            if not isinstance(self.model, LowerMobility):
                raise ValueError(f"evaluate returned a {k} x 6 J_x for a full-mobility model")
            wrenches = np.asarray(self.model.constraint_wrenches(pose), dtype=float)
            Jx[k:] = wrenches[:, WRENCH_TO_ROW]
            Jq[k:] = 0.0
        margins[:-1] = st.inverse_margins
        margins[-1] = st.forward_margin
        if st.margin_gradients is None:
            raise ValueError("evaluate(..., gradients=True) returned no margin gradients")
        G[...] = st.margin_gradients
