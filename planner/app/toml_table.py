"""Typed, validating access to the tables of a TOML file (scenario and sweep files).

Each value is checked for type, shape, finiteness and range as it is read; a bad value raises
:class:`~planner.errors.ScenarioError` with the file, the dotted key and what was expected.
"""

from __future__ import annotations

import difflib
import math
import os
import tomllib
from pathlib import Path
from typing import Any, TypedDict

import numpy as np

from ..errors import ScenarioError

__all__ = [
    "MAX_LENGTH_M",
    "MISSING",
    "Interval",
    "TomlTable",
    "in_unit",
    "is_number",
    "type_name",
]

#: Lengths above this (m) are taken as a unit mistake (millimetres written as metres).
MAX_LENGTH_M = 10.0


def is_number(x: Any) -> bool:
    """True for an int or float that is not a bool (TOML numbers)."""
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def type_name(x: Any) -> str:
    """A short description of a TOML value for error messages."""
    if isinstance(x, bool):
        return "a boolean"
    if isinstance(x, dict):
        return "a table"
    if isinstance(x, list):
        return f"a list of {len(x)}"
    if isinstance(x, str):
        return f"the string {x!r}"
    return f"{type(x).__name__} {x!r}"


class Interval(TypedDict, total=False):
    """The admissible interval of :meth:`TomlTable.number`, as a keyword bundle
    (``t.number(key, **interval)``): ``low``/``high`` bounds (absent = unbounded), each closed
    unless ``low_open``/``high_open``."""

    low: float
    high: float
    low_open: bool
    high_open: bool


#: Sentinel: the key is required.
MISSING = object()


class TomlTable:
    """One TOML table with its dotted prefix; remembers which keys were asked for.

    Every accessor validates the value it returns and raises
    :class:`~planner.errors.ScenarioError` naming the file and the dotted key; :meth:`finish`
    then rejects any key nobody asked for (a typo), suggesting the nearest known key.
    """

    def __init__(self, path: Path, prefix: str, data: Any) -> None:
        self.path = path
        self.prefix = prefix
        if not isinstance(data, dict):
            raise self.error("", f"expected a table, got {type_name(data)}")
        self.data = data
        self.known: set[str] = set()

    @classmethod
    def from_file(cls, path: str | os.PathLike[str]) -> TomlTable:
        """The root table of a TOML file.

        Raises
        ------
        ScenarioError
            If the file cannot be read or is not valid UTF-8 TOML (key ``""``).
        """
        path = Path(path)
        try:
            text = path.read_bytes()
        except OSError as exc:
            raise ScenarioError(str(path), "", f"cannot read the file ({exc.strerror})") from None
        try:
            data = tomllib.loads(text.decode("utf-8"))
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            raise ScenarioError(str(path), "", f"not valid TOML: {exc}") from None
        return cls(path, "", data)

    def dotted(self, key: str) -> str:
        return f"{self.prefix}.{key}" if self.prefix and key else (key or self.prefix)

    def error(self, key: str, message: str) -> ScenarioError:
        return ScenarioError(str(self.path), self.dotted(key), message)

    def has(self, key: str) -> bool:
        self.known.add(key)
        return key in self.data

    def raw(self, key: str, default: Any = MISSING, hint: str = "") -> Any:
        self.known.add(key)
        if key in self.data:
            return self.data[key]
        if default is MISSING:
            extra = f" ({hint})" if hint else ""
            strays = [k for k in self.data if k not in self.known]
            near = difflib.get_close_matches(key, strays, n=1, cutoff=0.5)
            if near:
                extra += f"; found {near[0]!r}: did you mean {key!r}?"
            raise self.error(key, f"missing required key{extra}")
        return default

    def number(
        self,
        key: str,
        default: Any = MISSING,
        *,
        low: float | None = None,
        high: float | None = None,
        low_open: bool = False,
        high_open: bool = False,
        unit: str = "",
    ) -> Any:
        x = self.raw(key, default, hint=f"a number{in_unit(unit)}")
        if key not in self.data:
            return x
        return self.check_number(key, x, low, high, low_open, high_open, unit)

    def check_number(
        self,
        key: str,
        x: Any,
        low: float | None,
        high: float | None,
        low_open: bool,
        high_open: bool,
        unit: str,
    ) -> float:
        if not is_number(x):
            raise self.error(key, f"expected a number{in_unit(unit)}, got {type_name(x)}")
        x = float(x)
        if not math.isfinite(x):
            raise self.error(key, f"must be finite, got {x}")
        bad_low = low is not None and (x <= low if low_open else x < low)
        bad_high = high is not None and (x >= high if high_open else x > high)
        if bad_low or bad_high:
            lo = "-inf" if low is None else f"{low:g}"
            hi = "inf" if high is None else f"{high:g}"
            interval = f"{'(' if low_open or low is None else '['}{lo}, {hi}"
            interval += ")" if high_open or high is None else "]"
            hint = ""
            if unit == "m" and high == MAX_LENGTH_M and x > high:
                hint = " (lengths are in metres, not millimetres)"
            raise self.error(key, f"must be in {interval}{in_unit(unit)}, got {x:g}{hint}")
        return x

    def length(self, key: str, default: Any = MISSING) -> Any:
        """A positive length in metres, at most :data:`MAX_LENGTH_M` (a larger one is taken as
        millimetres written as metres)."""
        return self.number(key, default, low=0.0, low_open=True, high=MAX_LENGTH_M, unit="m")

    def points(self, key: str, n: int) -> np.ndarray:
        """``n`` points ``(n, 3)`` in metres, each coordinate within :data:`MAX_LENGTH_M`."""
        pts = self.array(key, (n, 3), unit="m")
        if np.abs(pts).max() > MAX_LENGTH_M:
            raise self.error(key, "lengths are in metres; this looks like millimetres")
        return pts

    def unit_vectors(self, key: str, n: int) -> np.ndarray:
        """``n`` unit vectors ``(n, 3)`` (dimensionless; norms within ``1e-6`` of 1)."""
        v = self.array(key, (n, 3))
        norms = np.linalg.norm(v, axis=1)
        if np.any(np.abs(norms - 1) > 1e-6):
            raise self.error(key, f"each axis must be a unit vector, norms {norms}")
        return v

    def integer(
        self, key: str, default: Any = MISSING, *, low: int | None = None, high: int | None = None
    ) -> Any:
        x = self.raw(key, default, hint="an integer")
        if key not in self.data:
            return x
        if not isinstance(x, int) or isinstance(x, bool):
            raise self.error(key, f"expected an integer, got {type_name(x)}")
        if low is not None and x < low:
            raise self.error(key, f"must be at least {low}, got {x}")
        if high is not None and x > high:
            raise self.error(key, f"must be at most {high}, got {x:.4g}")
        return x

    def string(self, key: str, default: Any = MISSING, *, choices: tuple[str, ...] = ()) -> Any:
        x = self.raw(
            key, default, hint="one of " + ", ".join(map(repr, choices)) if choices else ""
        )
        if key not in self.data:
            return x
        if not isinstance(x, str):
            raise self.error(key, f"expected a string, got {type_name(x)}")
        if choices and x not in choices:
            near = difflib.get_close_matches(x, choices, n=1)
            dym = f"; did you mean {near[0]!r}?" if near else ""
            raise self.error(key, f"must be one of {', '.join(map(repr, choices))}, got {x!r}{dym}")
        return x

    def array(
        self,
        key: str,
        shape: tuple[int, ...],
        default: Any = MISSING,
        *,
        unit: str = "",
        scalar_ok: bool = False,
    ) -> Any:
        """A list (of lists) of numbers of the given shape (or one number if ``scalar_ok``)."""
        what = ("a number or " if scalar_ok else "") + shape_text(shape) + in_unit(unit)
        x = self.raw(key, default, hint=what)
        if key not in self.data:
            return x
        if scalar_ok and is_number(x):
            return self.check_number(key, x, None, None, False, False, unit)
        try:
            arr = to_array(x, shape)
        except ValueError:
            raise self.error(key, f"expected {what}, got {type_name(x)}") from None
        if not np.all(np.isfinite(arr)):
            raise self.error(key, "entries must be finite numbers")
        return arr

    def table(self, key: str, default: Any = MISSING) -> Any:
        """The sub-table ``key`` as a :class:`TomlTable`.

        A missing table gives ``default``: a dict default (e.g. ``{}`` for an optional table
        whose keys all have defaults) is wrapped in a :class:`TomlTable` with this key's prefix,
        so callers read it like a given one; any other default (e.g. ``None``) is returned as is.
        """
        x = self.raw(key, default, hint="a table")
        if key not in self.data and not isinstance(x, dict):
            return x
        return TomlTable(self.path, self.dotted(key), x)

    def tables(self, key: str) -> list[TomlTable]:
        x = self.raw(key, [])
        if not isinstance(x, list):
            raise self.error(key, f"expected a list of tables, got {type_name(x)}")
        return [TomlTable(self.path, f"{self.dotted(key)}[{i}]", item) for i, item in enumerate(x)]

    def finish(self) -> None:
        """Raise on the first key that nobody asked for, suggesting the nearest known key."""
        for key in self.data:
            if key not in self.known:
                near = difflib.get_close_matches(key, sorted(self.known), n=1, cutoff=0.5)
                dym = f"; did you mean {near[0]!r}?" if near else ""
                known = ", ".join(sorted(self.known)) or "none"
                raise self.error(key, f"unknown key{dym} (known keys here: {known})")


def in_unit(unit: str) -> str:
    """`` in <unit>`` for messages (empty when dimensionless)."""
    return f" in {unit}" if unit else ""


def shape_text(shape: tuple[int, ...]) -> str:
    if len(shape) == 1:
        return f"a list of {shape[0]} numbers"
    return f"a list of {shape[0]} lists of {shape[1]} numbers"


def to_array(x: Any, shape: tuple[int, ...]) -> np.ndarray:
    def ok(v: Any, dims: tuple[int, ...]) -> bool:
        if not dims:
            return is_number(v)
        return isinstance(v, list) and len(v) == dims[0] and all(ok(e, dims[1:]) for e in v)

    if not ok(x, shape):
        raise ValueError
    return np.asarray(x, dtype=float)
