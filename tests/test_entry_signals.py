"""Ctrl-C at any moment of ``screwplan``: exit 130 (or 0 when it had finished) in a few lines,
never a traceback.

The console entry point (:mod:`screwplan_cli`) installs its handler before the heavy imports,
so an interrupt while Python imports numpy, CasADi and the packages is one line and exit 130;
a sweep interrupted while its Dask local cluster starts closes the cluster and exits 130 without
the atexit ``AssertionError`` traceback of an interrupted cluster start. The delays are tried in
turn (the machine's speed decides which phase each one hits); nothing is timed.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import screwplan_cli

ROOT = Path(__file__).resolve().parents[1]
EXIT_INTERRUPTED = screwplan_cli.EXIT_INTERRUPTED


def _interrupted(args: list[str], delay: float, cwd: Path) -> tuple[int, str]:
    """Run ``python -m screwplan_cli *args``, SIGINT after ``delay`` s; exit code and stderr."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen(
        [sys.executable, "-m", "screwplan_cli", *args],
        cwd=cwd,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    time.sleep(delay)
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=300)
    return proc.returncode, err


def test_entry_point_is_the_wrapper() -> None:
    text = (ROOT / "pyproject.toml").read_text()
    assert 'screwplan = "screwplan_cli:run"' in text


def test_wrapper_imports_nothing_heavy() -> None:
    """Importing the wrapper alone loads neither planner nor numpy (the handler comes first)."""
    code = "import sys, screwplan_cli; print('planner' in sys.modules, 'numpy' in sys.modules)"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True
    )
    assert out.stdout.split() == ["False", "False"]


def test_wrapper_runs_the_command() -> None:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run(
        [sys.executable, "-m", "screwplan_cli", "list"],
        capture_output=True,
        text=True,
        env=env,
        cwd=ROOT,
        check=False,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert "pick_and_place" in proc.stdout


def test_sigint_during_imports_is_one_line(tmp_path: Path) -> None:
    """Interrupts early in the run: each exits 130 (0 if it had finished) with no traceback;
    at least one of them lands in the imports and says so in one line. One that lands in the
    interpreter's own start-up (importing ``site``, before the entry point exists) is outside
    the contract and retried later."""
    seen_import = False
    for delay in (0.3, 0.6, 1.0, 2.0, 3.0, 5.0):
        code, err = _interrupted(["list"], delay, tmp_path)
        if "init_import_site" in err:
            continue  # Python's own start-up (site), before any of our code runs: try later
        assert "Traceback" not in err, err
        assert code in (0, EXIT_INTERRUPTED), (code, err)
        if code == EXIT_INTERRUPTED:
            assert len(err.strip().splitlines()) == 1, err
            seen_import = seen_import or "while starting" in err
        if seen_import:
            break
    assert seen_import


def test_sigint_handler_restored_after_imports() -> None:
    """After the imports the command sees Python's KeyboardInterrupt (its own clean-up runs)."""
    code = (
        "import signal, screwplan_cli, planner.app.cli as c\n"
        "c.main = lambda: signal.getsignal(signal.SIGINT) is signal.default_int_handler or 9\n"
        "raise SystemExit(0 if screwplan_cli.main() is True else 1)\n"
    )
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, check=False
    )
    assert proc.returncode == 0, proc.stderr


def test_keyboard_interrupt_escaping_the_command_is_one_line() -> None:
    code = (
        "import screwplan_cli, planner.app.cli as c\n"
        "def boom():\n    raise KeyboardInterrupt\n"
        "c.main = boom\nraise SystemExit(screwplan_cli.main())\n"
    )
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, check=False
    )
    assert proc.returncode == EXIT_INTERRUPTED
    assert "Traceback" not in proc.stderr
    assert proc.stderr.strip() == "screwplan: interrupted"


_HALF_BUILT = """
import os, signal, sys, time
import planner.app.cli as c

class HalfBuilt:  # a native wrapper whose constructor the interrupt cuts before its handle
    def __init__(self):
        if {interrupt}:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(5)  # the handler raises KeyboardInterrupt here
        # no handle either way: without an interrupt the finaliser's error is a real one

    def __del__(self):
        self.handle

def cmd(args):
    HalfBuilt()
    return 0

c._cmd_list = cmd
code = c.main(["list"])
sys.stderr.write(f"code={{code}} handler={{signal.getsignal(signal.SIGINT).__name__}}\\n")
"""


def _run_half_built(interrupt: bool) -> str:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run(
        [sys.executable, "-c", _HALF_BUILT.format(interrupt=interrupt)],
        capture_output=True,
        text=True,
        env=env,
        check=False,
        timeout=300,
    )
    return proc.stderr


def test_interrupt_inside_a_constructor_leaves_no_finaliser_traceback() -> None:
    """A SIGINT that cuts a native wrapper's constructor (llvmlite while numba compiles) is one
    line: the half-built object's failing ``__del__`` is not printed after it."""
    err = _run_half_built(interrupt=True)
    assert "Traceback" not in err and "Exception ignored" not in err, err
    assert err.splitlines()[0] == "screwplan: interrupted; the previous outputs are unchanged"
    assert err.splitlines()[-1] == "code=130 handler=default_int_handler"


def test_finaliser_errors_without_an_interrupt_are_still_reported() -> None:
    """The filter is for the teardown after an interrupt only: before one, a failing
    ``__del__`` is printed as Python prints it, and the command's handler is restored."""
    err = _run_half_built(interrupt=False)
    assert "Exception ignored" in err and "AttributeError" in err, err
    assert err.splitlines()[-1] == "code=0 handler=default_int_handler"


_SWALLOWED = """
import os, signal, sys, time, weakref
import planner.app.cli as c

class Collected:
    pass

def callback(ref):  # a SIGINT that lands in a weakref callback: Python swallows it there
    os.kill(os.getpid(), signal.SIGINT)
    time.sleep(5)

def cmd(args):
    obj = Collected()
    ref = weakref.ref(obj, callback)
    del obj
    time.sleep(30)  # the command's own work: the interrupt must end it
    return 0

c._cmd_list = cmd
started = time.monotonic()
code = c.main(["list"])
sys.stderr.write(f"code={code} quick={time.monotonic() - started < 20}\\n")
"""


def test_interrupt_swallowed_by_a_weakref_callback_still_ends_the_command() -> None:
    """A SIGINT raised inside a weakref callback is handed back to the command, which ends
    with 130 at once instead of running on (and no "Exception ignored" report)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run(
        [sys.executable, "-c", _SWALLOWED],
        capture_output=True,
        text=True,
        env=env,
        check=False,
        timeout=300,
    )
    assert "Exception ignored" not in proc.stderr and "Traceback" not in proc.stderr, proc.stderr
    assert proc.stderr.splitlines()[-1] == "code=130 quick=True", proc.stderr


SWEEP = """
[sweep]
name = "tiny"
seed = 3
batch_size = 1

[sampling]
method = "grid"

[design]
motor_travel_m = 0.45

[parameters.platform_radius_m]
values = [0.08, 0.10]

[parameters.limb_length_m]
values = [0.25]

[regions.work]
x_m = [-0.05, 0.05]
y_m = [-0.05, 0.05]
z_m = [0.12, 0.2]
points = [3, 3, 2]

[[scores]]
name = "volume"
kind = "reachable_volume"
region = "work"
"""


@pytest.mark.parametrize("delay", [3.0, 8.0, 15.0])
def test_sigint_during_sweep_cluster_start_has_no_traceback(tmp_path: Path, delay: float) -> None:
    """SIGINT at several moments of a Dask sweep (imports, cluster start, evaluation): exit 130
    or 0, no traceback (the atexit AssertionError of an interrupted LocalCluster start)."""
    pytest.importorskip("distributed")
    sweep = tmp_path / "tiny.toml"
    sweep.write_text(SWEEP)
    args = ["sweep", str(sweep), "--no-plots", "--workers", "1", "-o", str(tmp_path / "o")]
    code, err = _interrupted(args, delay, tmp_path)
    assert "Traceback" not in err, err
    assert "AssertionError" not in err, err
    assert code in (0, EXIT_INTERRUPTED), (code, err)
