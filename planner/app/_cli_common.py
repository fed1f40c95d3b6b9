"""Pieces shared by the ``screwplan`` commands (:mod:`planner.app.cli`,
:mod:`planner.app.sweep_cli`).

Exit codes, the bad-input error that :func:`planner.app.cli.main` turns into exit code 2, messages
on
stderr, the rich console, folder names from scenario and sweep names, and the output folder.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path
from typing import Any

__all__ = [
    "EXIT_FAILED",
    "EXIT_OK",
    "EXIT_USAGE",
    "BadInputError",
    "console",
    "err",
    "output_dir",
    "slug",
    "unique_slugs",
]

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_USAGE = 2


class BadInputError(Exception):
    """Bad command-line input that is not about a scenario file (exit code 2)."""


def err(message: str) -> None:
    """Print ``screwplan: message`` on stderr."""
    print(f"screwplan: {message}", file=sys.stderr)


def console(stderr: bool = False) -> Any:
    """A :class:`rich.console.Console` on stdout (or stderr), 140 columns when not a terminal."""
    from rich.console import Console

    stream = sys.stderr if stderr else sys.stdout
    width = None if stream.isatty() else 140
    return Console(stderr=stderr, highlight=False, width=width)


def slug(name: str, fallback: str = "scenario") -> str:
    """``name`` as a safe folder name: runs of other characters than ``A-Za-z0-9_.-`` become
    ``-``, leading and trailing ``-`` and ``.`` are dropped (so no ``.``, ``..`` or hidden
    name), at most 100 characters; ``fallback`` when nothing is left. Never a path component
    other than a plain name."""
    s = re.sub(r"[^A-Za-z0-9_.-]+", "-", name)[:100].strip("-.")
    return s or fallback


def unique_slugs(names: list[str], fallback: str = "scenario") -> list[str]:
    """:func:`slug` of each name, made unique by ``-2``, ``-3``, ... suffixes (case-insensitive,
    so the folders stay apart on case-insensitive file systems too), in order."""
    seen: set[str] = set()
    out = []
    for name in names:
        base = slug(name, fallback)
        s, k = base, 1
        while s.lower() in seen:
            k += 1
            s = f"{base}-{k}"
        seen.add(s.lower())
        out.append(s)
    return out


def output_dir(out: Path) -> Path:
    """Create the output folder ``out`` (with its parents) and return it.

    Raises
    ------
    BadInputError
        When it cannot be created or is not a folder (naming ``-o``).
    """
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        reason = exc.strerror or str(exc)
        raise BadInputError(f"-o {out}: cannot create the output folder ({reason})") from None
    if not out.is_dir():
        raise BadInputError(f"-o {out}: not a folder")
    return out
