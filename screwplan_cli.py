"""The ``screwplan`` console entry point: Ctrl-C at any moment exits 130 in one line.

Python's imports of numpy, CasADi, numba and the packages take a second or more; a ``SIGINT``
then would raise :class:`KeyboardInterrupt` somewhere inside an import and print a traceback.
This module (standard library only) installs a handler before it imports
:mod:`planner.app.cli`: an interrupt during the imports prints one line and exits 130 at once
(nothing has been written yet). Once the imports are done Python's default handler is back, so
the command sees :class:`KeyboardInterrupt` (it keeps its outputs consistent and exits 130); one
that escapes the command is still reported in one line. An interrupted run ends without the
interpreter's finalisation (:func:`planner.app.cli.exit_process`).
"""

from __future__ import annotations

import os
import signal
import sys
from types import FrameType

__all__ = ["EXIT_INTERRUPTED", "main", "run"]

#: Exit code of an interrupted run (128 + SIGINT, as a shell reports it).
EXIT_INTERRUPTED = 130


def _interrupted_while_importing(signum: int, frame: FrameType | None) -> None:
    sys.stderr.write("screwplan: interrupted while starting; nothing was written\n")
    sys.stderr.flush()
    os._exit(EXIT_INTERRUPTED)


def main() -> int:
    """Install the import-time handler, import the command, run it; return its exit code."""
    signal.signal(signal.SIGINT, _interrupted_while_importing)
    from planner.app.cli import main as cli_main

    signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        return cli_main()
    except KeyboardInterrupt:
        sys.stderr.write("screwplan: interrupted\n")
        return EXIT_INTERRUPTED


def run() -> None:
    """The console script: :func:`main`, then the process ends with its code
    (:func:`planner.app.cli.exit_process`, imported by :func:`main` already)."""
    code = main()
    from planner.app.cli import exit_process

    exit_process(code)


if __name__ == "__main__":
    run()
