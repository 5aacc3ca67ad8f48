"""The bad-input probe format shared by ``test_bad_inputs.py`` and the probe lists it collects.

A probe is one thing a user can get wrong, and what pendjax must answer:

- ``raises``: an exception type (or tuple) and a regular expression the
  message must match; the expression must name the argument (or flag, or file)
  and say what is wrong with it, so a probe asserting only "some error" is a defect;
- ``warns``: a warning category and a regular expression (the call may also
  return normally);
- ``accepts``: the call returns and ``check(result)`` holds: documented acceptance
  (array-likes, numpy scalars), or a result whose flags say what went wrong.

Every probe runs under a wall-clock limit in the test module, so a probe that
hangs fails instead of stalling the suite.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Callable
from typing import Any


@dataclasses.dataclass(frozen=True)
class Probe:
    """One bad (or merely unusual) input and the answer pendjax owes it."""

    id: str
    call: Callable[[], Any]
    raises: tuple | None = None  # (exception type or tuple of them, regex)
    warns: tuple | None = None  # (warning category, regex)
    check: Callable[[Any], bool] | None = None  # for accepted inputs: what must hold of the result

    def __post_init__(self):
        given = [self.raises is not None, self.warns is not None, self.check is not None]
        if sum(given) != 1:
            raise ValueError(f"probe {self.id!r}: give exactly one of raises, warns, check")
        pattern = (self.raises or self.warns or (None, None))[1]
        if pattern is not None:
            re.compile(pattern)


def raises(id, call, exc, pattern):
    return Probe(id, call, raises=(exc, pattern))


def warns(id, call, category, pattern):
    return Probe(id, call, warns=(category, pattern))


def accepts(id, call, check):
    return Probe(id, call, check=check)
