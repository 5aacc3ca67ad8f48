"""JAX's persistent compilation cache, on by default for the ``pendjax`` command.

Compiling a batched rollout, its gradient or a tuning step takes seconds to
tens of seconds on a CPU, and every ``pendjax tune``, ``pendjax study run``
or ``pendjax robust`` process compiled the same programs again. JAX can keep
compiled executables on disk, keyed by the program, the jax/XLA versions,
the backend and the flags, and load them in a later process instead of
compiling (``jax_compilation_cache_dir``). :func:`enable_compilation_cache`
switches it on; the command does so before it compiles anything, so a
second identical ``pendjax tune`` starts faster (figures in
``docs/benchmarks.md``).

Opt out with ``PENDJAX_COMPILATION_CACHE=0`` (or ``off``/``false``/``no``);
``PENDJAX_COMPILATION_CACHE=/some/dir`` puts the cache there. The default
folder is ``$XDG_CACHE_HOME/pendjax/jax`` (``~/.cache/pendjax/jax``). A
Python user calls :func:`enable_compilation_cache` once, or sets JAX's own
options; importing pendjax changes nothing.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["enable_compilation_cache", "default_cache_dir", "cache_setting"]

_OFF = ("0", "off", "false", "no")


def default_cache_dir() -> Path:
    """``$XDG_CACHE_HOME/pendjax/jax``, or ``~/.cache/pendjax/jax``."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "pendjax" / "jax"


def cache_setting() -> Path | None:
    """The folder ``PENDJAX_COMPILATION_CACHE`` asks for: None when opted out, else a path (default folder if unset)."""
    value = os.environ.get("PENDJAX_COMPILATION_CACHE", "").strip()
    if value.lower() in _OFF:
        return None
    if value.lower() in ("", "1", "on", "true", "yes"):
        return default_cache_dir()
    return Path(value).expanduser()


def enable_compilation_cache(path: str | os.PathLike | None = None, *, min_compile_seconds: float = 0.1) -> Path | None:
    """Keep compiled programs in ``path`` and reuse them across processes.

    Parameters
    ----------
    path : path-like, optional
        The cache folder (created if missing). Default: :func:`cache_setting`,
        i.e. ``PENDJAX_COMPILATION_CACHE`` or :func:`default_cache_dir`; when
        that variable opts out, nothing is changed.
    min_compile_seconds : float
        Programs that compiled faster than this are not written (reading a
        tiny entry costs about as much as compiling it). 0.1 s: the first
        calls of ``place``, ``linearize`` and ``simulate`` compile one
        program of 0.2-0.5 s each, which a second process then loads in about
        half the time (``pendjax bench first-call``).

    Returns
    -------
    Path or None
        The folder in use, or None when opted out or the folder cannot be
        created (the cache is a speed-up, never a reason to fail: a warning
        says why).
    """
    import warnings

    import jax

    if not (isinstance(min_compile_seconds, (int, float)) and min_compile_seconds >= 0):
        raise ValueError(f"min_compile_seconds must be a non-negative number, got {min_compile_seconds!r}")
    folder = cache_setting() if path is None else Path(path).expanduser()
    if folder is None:
        return None
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        warnings.warn(f"pendjax: compilation cache disabled, cannot create {folder}: {e}", RuntimeWarning, stacklevel=2)
        return None
    jax.config.update("jax_compilation_cache_dir", str(folder))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", float(min_compile_seconds))
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return folder
