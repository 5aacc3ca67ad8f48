"""Count the programs XLA compiles, from JAX's own compilation events.

pendjax keys its programs on structure (shapes, dtypes, static choices) and
passes values (plant parameters, gains, bounds, limits, seeds, start values)
as traced arguments, so work of the same structure compiles nothing new.
:func:`count_compiles` is how that is checked, in the tests and in
``pendjax bench``, and how a user can check it for their own code::

    with pendjax.count_compiles() as log:
        pendjax.tune.tune(problem, steps=10)
    print(log.n, log.seconds, log.names)

It listens to ``/jax/core/compile/backend_compile_duration`` (one event per
program handed to XLA, whether XLA compiles it or loads it from the
persistent cache) and ``/jax/compilation_cache/cache_hits``.
"""

from __future__ import annotations

import dataclasses
import threading
from typing import Any

__all__ = ["CompileLog", "count_compiles"]

_BACKEND_COMPILE = "/jax/core/compile/backend_compile_duration"
_CACHE_HIT = "/jax/compilation_cache/cache_hits"

_lock = threading.Lock()
_active: list[CompileLog] = []
_installed = False


@dataclasses.dataclass
class CompileLog:
    """The programs compiled while a :func:`count_compiles` block ran.

    Attributes
    ----------
    names : list of str
        The name of each program (the jitted function's), in order.
    durations : list of float
        Seconds each took (compiling, or loading from the persistent cache).
    cache_hits : int
        How many of them came from the persistent compilation cache.
    """

    names: list[str] = dataclasses.field(default_factory=list)
    durations: list[float] = dataclasses.field(default_factory=list)
    cache_hits: int = 0

    @property
    def n(self) -> int:
        """Number of programs."""
        return len(self.names)

    @property
    def seconds(self) -> float:
        """Total seconds spent on them."""
        return float(sum(self.durations))

    def __enter__(self) -> CompileLog:
        _install()
        with _lock:
            _active.append(self)
        return self

    def __exit__(self, *exc: Any) -> None:
        with _lock:
            if self in _active:
                _active.remove(self)


def _on_duration(event: str, duration_secs: float, **kwargs: Any) -> None:
    # The parameter is named as jax.monitoring's listener protocol names it (JAX passes it positionally).
    if event != _BACKEND_COMPILE:
        return
    with _lock:
        for log in _active:
            log.names.append(str(kwargs.get("fun_name", "?")))
            log.durations.append(float(duration_secs))


def _on_event(event: str, **kwargs: Any) -> None:
    if event != _CACHE_HIT:
        return
    with _lock:
        for log in _active:
            log.cache_hits += 1


def _install() -> None:
    global _installed
    with _lock:
        if _installed:
            return
        import jax.monitoring

        jax.monitoring.register_event_duration_secs_listener(_on_duration)
        jax.monitoring.register_event_listener(_on_event)
        _installed = True


def count_compiles() -> CompileLog:
    """A context manager that records every program compiled inside it.

    Returns
    -------
    CompileLog
        Filled while the block runs; blocks may nest (each sees its own and
        its inner blocks' programs).
    """
    return CompileLog()
