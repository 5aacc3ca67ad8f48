"""The bad-input set: every ``PROBES`` list of ``tests/probes_*.py``, one test per probe.

Each probe (format: ``tests/probes.py``) is one thing a hostile but fair user
can get wrong, and what pendjax owes them: an error naming the argument and
the problem, a warning, or documented acceptance (array-likes, numpy scalars)
or a result whose flags say what went wrong. Every probe runs under a
wall-clock limit, so one that hangs fails instead of stalling the suite.

Probe modules are found by name, so a new list (``probes_NAME.py``) joins by
existing; one that does not import fails its own test while the other
modules' probes still run.
"""

from __future__ import annotations

import faulthandler
import importlib
import re
import signal
import sys
import threading
import traceback
import warnings
from pathlib import Path

import pytest

from probes import Probe

HERE = Path(__file__).resolve().parent
#: Seconds a probe may take (the slowest compile a tiny rollout, or start a helper process).
LIMIT_S = 60


def _collect():
    probes, broken = [], []
    for path in sorted(HERE.glob("probes_*.py")):
        try:
            module = importlib.import_module(path.stem)
            found = list(module.PROBES)
        except Exception:  # reported as a failure of its own; the other modules' probes still run
            broken.append((path.stem, traceback.format_exc(limit=3)))
            continue
        probes += [(path.stem, p) for p in found]
    return probes, broken


PROBES, BROKEN = _collect()


class ProbeTimeout(Exception):
    pass


def _alarm(signum, frame):
    raise ProbeTimeout(f"the probe ran past {LIMIT_S} s")


def _run(probe: Probe) -> str:
    """Run ``probe`` and check what pendjax owed; returns which of the three it was checked as."""
    if probe.raises is not None:
        exc, pattern = probe.raises
        with pytest.raises(exc) as info:
            probe.call()
        message = str(info.value)
        assert re.search(pattern, message, re.S), (
            f"{probe.id}: {type(info.value).__name__}: {message!r}\ndoes not match {pattern!r}"
        )
        return "raises"
    elif probe.warns is not None:
        category, pattern = probe.warns
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            probe.call()
        messages = [str(w.message) for w in caught if issubclass(w.category, category)]
        assert any(re.search(pattern, m, re.S) for m in messages), (
            f"{probe.id}: no {category.__name__} matching {pattern!r}; got {[str(w.message) for w in caught]}"
        )
        return "warns"
    else:
        result = probe.call()
        assert probe.check(result), f"{probe.id}: accepted, but the check fails on {result!r}"[:2000]
        return "accepts"


@pytest.mark.parametrize("entry", PROBES, ids=[f"{p.id}" for _, p in PROBES])
def test_probe(entry):
    module, probe = entry
    # The alarm interrupts Python code; a probe stuck in compiled code is named by faulthandler's dump instead.
    main = threading.current_thread() is threading.main_thread()
    if main:
        previous = signal.signal(signal.SIGALRM, _alarm)
        signal.setitimer(signal.ITIMER_REAL, LIMIT_S)
    faulthandler.dump_traceback_later(LIMIT_S + 30, exit=False, file=sys.stderr)
    try:
        checked = _run(probe)
    finally:
        if main:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, previous)
        faulthandler.cancel_dump_traceback_later()
    # A probe states exactly one expectation (Probe refuses otherwise); that one, and no other, was checked.
    expected = "raises" if probe.raises is not None else "warns" if probe.warns is not None else "accepts"
    assert checked == expected, (probe.id, expected, checked)


def test_every_probe_module_imports():
    assert not BROKEN, "\n\n".join(f"{name} does not import:\n{error}" for name, error in BROKEN)


def test_probe_ids_are_unique_and_the_set_is_large():
    ids = [p.id for _, p in PROBES]
    assert len(ids) == len(set(ids)), sorted({i for i in ids if ids.count(i) > 1})
    own = [p for m, p in PROBES if m != "probes_synthesis"]
    assert len(own) >= 150, len(own)
