"""Results on disk: atomic JSON and text writes, run metadata.

Named ``storage`` so as not to shadow the standard library's ``io``.
"""

from __future__ import annotations

import json
import math
import os
import platform
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = [
    "to_jsonable",
    "save_json",
    "load_json",
    "save_text",
    "save_figure",
    "run_metadata",
    "RunFolderError",
    "writable_folder",
    "run_lock",
    "RunLock",
]


def to_jsonable(obj: Any) -> Any:
    """Convert arrays, numpy scalars and tuples to plain JSON types; NaN/Inf become None.

    Complex numbers (poles) become ``{"real": ..., "imag": ...}``.
    """
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if hasattr(obj, "__array__") and not isinstance(obj, (str, bytes)):
        arr = np.asarray(obj)
        if arr.ndim == 0:
            return to_jsonable(arr.item())
        return to_jsonable(arr.tolist())
    if isinstance(obj, (complex, np.complexfloating)):
        return {"real": to_jsonable(float(obj.real)), "imag": to_jsonable(float(obj.imag))}
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.floating,)):
        return to_jsonable(float(obj))
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    return obj


class RunFolderError(ValueError):
    """A run folder cannot be used: another live run holds it, or it is a file, or it cannot be created or written."""


def _atomic_write(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` so that a reader sees the old file or the new one, never a part.

    A temporary file in the same folder, flushed and fsynced, renamed over
    ``path``, and the folder fsynced so the rename survives a power cut.
    The file gets the mode a plain ``open()`` would give it (0666 less the
    umask), not ``mkstemp``'s 0600.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        raise RunFolderError(f"{path}: cannot write it, a part of {path.parent} is a file, not a folder") from None
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    _fsync_folder(path.parent)


def _fsync_folder(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:  # a platform without directory handles (Windows): the rename is what it offers
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _umask() -> int:
    """The process's umask, read without changing it where the platform allows.

    ``os.umask`` can only be read by setting it, which for a moment gives
    every file another thread creates mode 0666; Linux reports it in
    ``/proc/self/status``.
    """
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def save_json(path: str | os.PathLike, obj: Any) -> Path:
    """Write ``obj`` as indented JSON atomically (temporary file, fsync, rename)."""
    path = Path(path)
    try:
        text = json.dumps(to_jsonable(obj), indent=2, allow_nan=False)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{path}: cannot be written as JSON ({e})") from None
    _atomic_write(path, (text + "\n").encode())
    return path


def read_text(path: str | os.PathLike, kind: str, error: type[Exception] = ValueError) -> str:
    """The text of ``path``; a missing, unreadable or non-text file raises ``error`` naming it.

    Parameters
    ----------
    path : str or path-like
    kind : str
        ``"FORMAT noun"``, what the file should be: ``"JSON file"`` gives
        "no such file", "is a folder, not a JSON file", "not valid JSON".
    error : exception class
        Raised with the message (a ``ValueError`` subclass keeps a caller's own type).
    """
    path = Path(path)
    fmt, noun = kind.split(" ", 1)
    try:
        return path.read_text()
    except FileNotFoundError:
        raise error(f"{path}: no such {noun}") from None
    except IsADirectoryError:
        raise error(f"{path}: is a folder, not a {kind}") from None
    except UnicodeDecodeError:
        raise error(f"{path}: not valid {fmt} (not UTF-8 text)") from None
    except OSError as e:
        raise error(f"{path}: cannot read the {noun} ({e.strerror or e})") from None


def load_json(path: str | os.PathLike) -> Any:
    """Read a JSON file; a missing or corrupt file raises ``ValueError`` naming it."""
    text = read_text(path, "JSON file")
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise ValueError(f"{Path(path)}: not valid JSON ({e})") from None


def save_text(path: str | os.PathLike, text: str) -> Path:
    """Write text atomically."""
    path = Path(path)
    _atomic_write(path, text.encode())
    return path


def save_figure(fig: Figure, path: str | os.PathLike, dpi: int = 110) -> Path:
    """Save a matplotlib figure atomically, as the format its suffix names (PNG by default), creating the folder."""
    import io as _io

    path = Path(path)
    buf = _io.BytesIO()
    fig.savefig(buf, format=path.suffix.lstrip(".").lower() or "png", dpi=dpi)
    _atomic_write(path, buf.getvalue())
    return path


# ------------------------------------------------------------------ run folders


def writable_folder(path: str | os.PathLike, name: str = "out") -> Path:
    """``path`` as a folder that exists and can be written, created if needed; a :class:`RunFolderError` naming
    ``name`` if it is a file, sits under a file, or cannot be created or written.

    Meant for the boundary, before a long computation whose results go there.
    """
    if isinstance(path, bool) or not isinstance(path, (str, os.PathLike)):
        raise RunFolderError(f"{name} must be a folder path, got {type(path).__name__} {path!r}")
    if os.fspath(path) == "":
        raise RunFolderError(f"{name} must be a folder path, got an empty string")
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise RunFolderError(f"{name}: {path} is a file, not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        raise RunFolderError(f"{name}: cannot create {path}: a part of its path is a file, not a folder") from None
    except OSError as e:
        raise RunFolderError(f"{name}: cannot create the folder {path} ({e.strerror or e})") from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise RunFolderError(f"{name}: the folder {path} is not writable")
    return path


LOCK_NAME = ".pendjax-run.lock"

#: realpath -> [file descriptor, depth] of the run folders this process holds (re-entrant within a process).
_HELD: dict = {}


class RunLock:
    """The lock of a run folder, held by this process (see :func:`run_lock`)."""

    def __init__(self, folder: Path):
        self.folder = Path(folder)
        self._key = os.path.realpath(self.folder)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.release()
        return False

    def release(self) -> None:
        entry = _HELD.get(self._key)
        if entry is None:
            return
        entry[1] -= 1
        if entry[1] > 0:
            return
        del _HELD[self._key]
        fd = entry[0]
        try:
            # Unlink before unlocking: a process waiting on this file then finds it gone (it checks the
            # inode after locking) and retries on a fresh one, so two runs never both hold the folder.
            os.unlink(self.folder / LOCK_NAME)
        except OSError:
            pass
        _unlock(fd)
        os.close(fd)


def run_lock(folder: str | os.PathLike, name: str = "out") -> RunLock:
    """Lock the run folder ``folder`` for this process: a second run into a live folder is refused.

    The folder is created if needed (a :class:`RunFolderError` naming
    ``name`` if it cannot be). The lock is an exclusive ``flock`` on
    ``folder/.pendjax-run.lock``, which records the holder's pid, host and
    start time: the kernel releases it when the holder exits, however it
    exits, so a lock left by a killed run is stale and taken over. Where
    ``flock`` is not available the recorded pid decides: a lock whose
    process is gone (on this host) is taken over. Re-entrant within one
    process (the CLI holds the folder across a run and its report). Use as
    a context manager, or call :meth:`RunLock.release`.

    Raises
    ------
    RunFolderError
        If another live process holds the folder, naming it.
    """
    folder = writable_folder(folder, name)
    lock = RunLock(folder)
    entry = _HELD.get(lock._key)
    if entry is not None:
        entry[1] += 1
        return lock
    path = folder / LOCK_NAME
    for _ in range(20):
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
        try:
            locked = _try_lock(fd, path)
        except BaseException:
            os.close(fd)
            raise
        if not locked:
            holder = _read_holder(path)
            os.close(fd)
            raise RunFolderError(
                f"{name}: {folder} is in use by another run ({holder}); wait for it to finish, or choose another folder"
            )
        try:
            same = os.stat(path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        _unlock(fd)  # the holder removed the file between our open and our lock: try again on the new one
        os.close(fd)
    else:  # pragma: no cover - only under a storm of runs starting and stopping
        raise RunFolderError(f"{name}: could not lock {folder}: its lock file keeps changing")
    record = json.dumps({"pid": os.getpid(), "host": platform.node(), "started": _now()}).encode()
    os.ftruncate(fd, 0)
    os.pwrite(fd, record, 0)
    _HELD[lock._key] = [fd, 1]
    return lock


def _now() -> str:
    import datetime

    return datetime.datetime.now().isoformat(timespec="seconds")


def _read_holder(path: Path) -> str:
    try:
        info = json.loads(Path(path).read_text() or "{}")
    except (OSError, ValueError):
        info = {}
    if not info.get("pid"):
        return "its lock is held"
    return f"pid {info['pid']} on {info.get('host', '?')}, since {info.get('started', '?')}"


def _try_lock(fd: int, path: Path) -> bool:
    """Take the exclusive lock without waiting; False if a live process holds it."""
    try:
        import fcntl
    except ImportError:
        fcntl = None  # type: ignore[assignment]  # no flock here (Windows): the pid decides
    if fcntl is not None:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return True
        except BlockingIOError:
            return False
        except OSError:  # a file system without flock (some network mounts): the pid decides
            pass
    return not _pid_alive(path)


def _unlock(fd: int) -> None:
    try:
        import fcntl

        fcntl.flock(fd, fcntl.LOCK_UN)
    except (ImportError, OSError):
        pass


def _pid_alive(path: Path) -> bool:
    """True if the lock file names a process, on this host, that is still running (and is not us)."""
    try:
        info = json.loads(Path(path).read_text() or "{}")
    except (OSError, ValueError):
        return False
    pid, host = info.get("pid"), info.get("host")
    if not isinstance(pid, int) or pid == os.getpid():
        return False
    if host not in (None, platform.node()):  # another machine's run: its pid says nothing here, assume it lives
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # it exists, owned by someone else
        return True
    return True


def run_metadata() -> dict:
    """Versions, devices and the x64 flag: what a result needs to be reproduced."""
    import control
    import jax
    import matplotlib
    import optax
    import scipy

    from . import __version__

    return {
        "pendjax": __version__,
        "jax": jax.__version__,
        "jaxlib": getattr(jax.lib, "__version__", None) or jax.__version__,
        "optax": optax.__version__,
        "control": control.__version__,
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "matplotlib": matplotlib.__version__,
        "python": platform.python_version(),
        "platform": platform.platform(),
        "x64": bool(jax.config.jax_enable_x64),  # type: ignore[attr-defined]  # options are dynamic attributes
        "devices": [str(d) for d in jax.devices()],
        "backend": jax.default_backend(),
    }
