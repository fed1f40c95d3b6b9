"""Helpers shared by the robots' ``[robot]`` table readers and specs."""

from __future__ import annotations

from typing import TypeVar

import numpy as np

from ...errors import InvalidArgumentError
from ..toml_table import TomlTable

__all__ = [
    "circumradius",
    "exclusive_designs",
    "finite_max",
    "given",
    "no_branches",
    "zero_offset",
]


def zero_offset() -> np.ndarray:
    """The default tool offset of a spec: the tool centre point at P, ``(3,)`` zeros."""
    return np.zeros(3)


_T = TypeVar("_T")


def given(value: _T | None, name: str, design: str) -> _T:
    """``value`` of a spec field that the ``design`` (symmetric or general) needs.

    Raises
    ------
    InvalidArgumentError
        Naming the field when it is ``None``.
    """
    if value is None:
        raise InvalidArgumentError(name, f"the {design} design needs {name}; it is None")
    return value


def circumradius(points: np.ndarray) -> float:
    """The largest distance of ``points`` ``(k, 3)`` from the origin of their frame, m (a
    design's platform circumradius when they are its platform points)."""
    return float(np.linalg.norm(points, axis=1).max())


def finite_max(upper: np.ndarray, default: float) -> float:
    """The largest finite entry of ``upper`` (m), or ``default`` when none is finite."""
    upper = np.asarray(upper, dtype=float)
    finite = upper[np.isfinite(upper)]
    return float(finite.max()) if finite.size else default


def exclusive_designs(t: TomlTable, general: tuple[str, ...], symmetric: tuple[str, ...]) -> bool:
    """True for the general design; refuses keys of both designs."""
    given_general = [k for k in general if t.has(k)]
    given_symmetric = [k for k in symmetric if t.has(k)]
    if given_general and given_symmetric:
        raise t.error(
            given_general[0],
            f"give either the symmetric design ({', '.join(symmetric)}) or the general one "
            f"({', '.join(general)}), not both",
        )
    t.known.update((*general, *symmetric))
    return bool(given_general)


def no_branches(t: TomlTable, robot: str) -> None:
    """Refuse a ``branches`` key on a ``robot`` without inverse-kinematics branches."""
    t.known.add("branches")
    if t.has("branches"):
        raise t.error("branches", f"a {robot} robot has no IK branches; remove the key")
