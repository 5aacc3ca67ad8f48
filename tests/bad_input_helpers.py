"""Shared objects and helpers of the bad-input probes (``tests/probes_*.py``).

Objects are built lazily and once (presets run a pole placement), and every
accepted-input probe that simulates uses the same plant, controller, step and
horizon, so that they share one compiled program. CLI probes run
``pendjax.cli.main`` in-process and turn a non-zero exit into
:class:`CLIExit` (whose message is the exit code and stderr), so they fit
the ``raises(id, call, exc, regex)`` format.
"""

from __future__ import annotations

import atexit
import contextlib
import functools
import io
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import jax.numpy as jnp
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
#: Exactly representable in float32, so a numpy float32 step reuses the float64 step's program.
DT = 2.0**-10
#: The horizon of every accepted-input rollout.
N = 4


@functools.cache
def plant():
    from pendjax.plants import cartpole_000

    return cartpole_000()


@functools.cache
def ctrl():
    from pendjax.controllers import presets

    return presets.pole_placement_000(-10.0)


#: The default LQR start of ``pendjax tune`` (Q = I, R = 1) on the 000 rod: its closed loop has a pole at -886 1/s.
K_LQR_000 = [[-1.0, -6.16920606, -1.47537732, -1.14888495]]


def x0(theta=0.1):
    return jnp.array([0.0, theta, 0.0, 0.0])


def sim(**kw):
    """``pendjax.simulate`` of the shared loop; keyword arguments override (plant, controller, x0 too)."""
    import pendjax as pj

    args = dict(plant=plant(), controller=ctrl(), x0=x0(), n_steps=N, dt=DT)
    args.update(kw)
    return pj.simulate(args.pop("plant"), args.pop("controller"), args.pop("x0"), **args)


def sim_batch(**kw):
    import pendjax as pj

    args = dict(plant=plant(), controller=ctrl(), x0=jnp.zeros((3, 4)) + x0(), n_steps=N, dt=DT)
    args.update(kw)
    return pj.simulate_batch(args.pop("plant"), args.pop("controller"), args.pop("x0"), **args)


def finite(traj) -> bool:
    return bool(np.all(np.asarray(traj.is_finite())))


def recorded(call):
    """Run ``call`` recording warnings; returns ``(result, [messages])``."""
    import warnings

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = call()
    return result, [f"{w.category.__name__}: {w.message}" for w in caught]


# ------------------------------------------------------------------ scratch folders


_BASE = Path(tempfile.mkdtemp(prefix="pendjax-bad-inputs-"))
atexit.register(shutil.rmtree, _BASE, ignore_errors=True)


def scratch() -> Path:
    """A fresh empty folder, removed when the process exits."""
    return Path(tempfile.mkdtemp(dir=_BASE))


def a_file(text="not a folder\n") -> Path:
    path = scratch() / "a_file"
    path.write_text(text)
    return path


# ------------------------------------------------------------------ the CLI in-process


class CLIExit(Exception):
    """``pendjax`` ended with a non-zero exit; the message is ``exit CODE: STDERR``."""

    def __init__(self, code, err):
        super().__init__(f"exit {code}: {err.strip()}")
        self.code, self.err = code, err


def cli(*argv):
    """``pendjax.cli.main(argv)`` in this process; ``(stdout, stderr)`` on exit 0, else :class:`CLIExit`."""
    from pendjax.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main([str(a) for a in argv])
        except SystemExit as e:  # argparse
            code = e.code if isinstance(e.code, int) else 1
    if code:
        raise CLIExit(code, err.getvalue())
    return out.getvalue(), err.getvalue()


# ------------------------------------------------------------------ another process holding a run folder


_HOLDER = """
import importlib.util, sys, time
spec = importlib.util.spec_from_file_location("storage", sys.argv[1])
storage = importlib.util.module_from_spec(spec)
spec.loader.exec_module(storage)
lock = storage.run_lock(sys.argv[2])
print("locked", flush=True)
time.sleep(120)
"""


@contextlib.contextmanager
def holder(folder):
    """A separate process (pendjax's storage module alone: it starts in a blink) holding the run lock of ``folder``;
    SIGKILLed on exit unless the body already killed it."""
    proc = subprocess.Popen(
        [sys.executable, "-c", _HOLDER, str(ROOT / "pendjax" / "storage.py"), str(folder)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        line = proc.stdout.readline()
        if line.strip() != "locked":
            raise RuntimeError(f"the holder did not lock {folder}: {line!r} {proc.stderr.read()!r}")
        yield proc
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
        proc.stdout.close()
        proc.stderr.close()


def kill(proc):
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=10)


def dead_pid() -> int:
    """The pid of a process that has exited (and been reaped)."""
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def with_umask(mask, call):
    old = os.umask(mask)
    try:
        return call()
    finally:
        os.umask(old)


def elapsed(call):
    t = time.perf_counter()
    result = call()
    return result, time.perf_counter() - t
