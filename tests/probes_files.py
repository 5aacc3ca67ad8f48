"""Files and folders: results and checkpoints written atomically with the user's file mode, run folders locked
(a live holder refuses a second run, a dead one's lock is taken over), unreadable files named, nothing lost."""

from __future__ import annotations

import json
import os
import stat

import jax.numpy as jnp
import numpy as np

from bad_input_helpers import a_file, dead_pid, holder, kill, plant, scratch, with_umask
from pendjax import storage
from pendjax.animation import animate, load_trajectory, save_trajectory
from pendjax.sim import Trajectory
from pendjax.storage import LOCK_NAME, RunFolderError, run_lock
from probes import accepts, raises

V = ValueError


def traj(T=3, batch=None):
    shape = () if batch is None else (batch,)
    return Trajectory(
        ts=np.zeros(shape + (T,)) + np.arange(T), xs=np.zeros(shape + (T, 4)), us=np.zeros(shape + (T - 1, 1))
    )


def mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


def json_mode(mask):
    path = scratch() / "r.json"
    with_umask(mask, lambda: storage.save_json(path, {"a": 1}))
    return mode(path)


def checkpoint_mode(mask):
    from pendjax.tune.checkpoint import read_checkpoint_meta, save_checkpoint

    path = scratch() / "checkpoint.npz"
    state = {
        "trainable": [jnp.ones(2)],
        "opt_state": (),
        "best": None,
        "step": 3,
        "n_rejected": 0,
        "lr_scale": 1.0,
        "history": [],
        "best_step": None,
        "best_score": None,
    }
    with_umask(mask, lambda: save_checkpoint(path, state, {"config": None}))
    assert read_checkpoint_meta(path)["step"] == 3
    return mode(path)


def trajectory_mode(mask):
    path = scratch() / "t.npz"
    with_umask(mask, lambda: save_trajectory(path, traj(), plant(), "x"))
    return mode(path)


def overwrite_leaves_no_temporaries():
    folder = scratch()
    for i in range(3):
        storage.save_json(folder / "r.json", {"i": i})
    return sorted(p.name for p in folder.iterdir()), storage.load_json(folder / "r.json")


def reentrant_lock():
    folder = scratch()
    with run_lock(folder):
        with run_lock(folder):  # the CLI holds the folder across tune() and its report
            pass
        inside = (folder / LOCK_NAME).exists()
    return inside, (folder / LOCK_NAME).exists()


def released_on_error():
    folder = scratch()
    try:
        with run_lock(folder):
            raise KeyError("boom")
    except KeyError:
        pass
    with run_lock(folder):
        return True


def stale_lock_file():
    """A lock file left by a process that is gone (no one holds its flock): taken over, and rewritten as ours."""
    folder = scratch()
    (folder / LOCK_NAME).write_text(json.dumps({"pid": dead_pid(), "host": os.uname().nodename, "started": "then"}))
    with run_lock(folder):
        return json.loads((folder / LOCK_NAME).read_text())["pid"] == os.getpid()


def taken_over_after_sigkill():
    folder = scratch()
    with holder(folder) as proc:
        kill(proc)  # SIGKILL: no cleanup ran, its lock file is still there
        assert (folder / LOCK_NAME).exists()
        with run_lock(folder):
            return json.loads((folder / LOCK_NAME).read_text())["pid"] == os.getpid()


def refused_while_held():
    folder = scratch()
    with holder(folder):
        run_lock(folder)


def truncated(path_maker):
    path = path_maker()
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    return path


def saved_trajectory():
    path = scratch() / "t.npz"
    save_trajectory(path, traj(), plant(), "x")
    return path


def wrong_plant_type():
    path = scratch() / "t.npz"
    np.savez(
        path,
        ts=np.arange(3.0),
        xs=np.zeros((3, 4)),
        us=np.zeros((2, 1)),
        meta=np.array(json.dumps({"plant": {"type": "Segway", "fields": {}}, "label": ""})),
    )
    return path


def animate_args(**kw):
    args = dict(trajectories=[traj()], plants=plant(), labels=["a"], path=scratch() / "a.gif")
    args.update(kw)
    return animate(**args)


PROBES = [
    # ---------------------------------------------------------------- atomic writes with the user's mode
    accepts("files/json-mode-follows-umask-022", lambda: json_mode(0o022), lambda m: m == 0o644),
    accepts("files/json-mode-follows-umask-077", lambda: json_mode(0o077), lambda m: m == 0o600),
    accepts("files/json-mode-follows-umask-002", lambda: json_mode(0o002), lambda m: m == 0o664),
    accepts("files/checkpoint-mode-follows-umask", lambda: checkpoint_mode(0o022), lambda m: m == 0o644),
    accepts("files/trajectory-mode-follows-umask", lambda: trajectory_mode(0o027), lambda m: m == 0o640),
    accepts(
        "files/overwrite-leaves-no-temporaries", overwrite_leaves_no_temporaries, lambda r: r == (["r.json"], {"i": 2})
    ),
    raises(
        "files/json-under-a-file",
        lambda: storage.save_json(a_file() / "r.json", {}),
        RunFolderError,
        r"r\.json: cannot write it, a part of .*a_file is a file, not a folder",
    ),
    raises(
        "files/json-unserialisable",
        lambda: storage.save_json(scratch() / "r.json", {"f": print}),
        V,
        r"r\.json: cannot be written as JSON .*builtin_function_or_method",
    ),
    raises("files/json-missing", lambda: storage.load_json(scratch() / "none.json"), V, r"none\.json: no such file"),
    raises("files/json-a-folder", lambda: storage.load_json(scratch()), V, r"is a folder, not a JSON file"),
    raises("files/json-corrupt", lambda: storage.load_json(a_file("{not json")), V, r"a_file: not valid JSON"),
    raises("files/json-binary", lambda: storage.load_json(_binary()), V, r"b\.json: not valid JSON"),
    # ---------------------------------------------------------------- run folders
    accepts("lock/reentrant-in-one-process", reentrant_lock, lambda r: r == (True, False)),
    accepts("lock/released-when-the-run-raises", released_on_error, bool),
    accepts("lock/stale-lock-file-taken-over", stale_lock_file, bool),
    accepts("lock/taken-over-after-the-holder-is-sigkilled", taken_over_after_sigkill, bool),
    raises(
        "lock/refused-while-a-live-process-holds-it",
        refused_while_held,
        RunFolderError,
        r"out: .* is in use by another run \(pid \d+ on .*, since .*\); wait for it to finish, or choose another "
        r"folder",
    ),
    raises(
        "lock/folder-is-a-file",
        lambda: run_lock(a_file()),
        RunFolderError,
        r"out: .*a_file is a file, not a "
        r"folder",
    ),
    raises("lock/folder-a-number", lambda: run_lock(7), RunFolderError, r"out must be a folder path, got int 7"),
    raises(
        "lock/folder-empty-string",
        lambda: run_lock(""),
        RunFolderError,
        r"out must be a folder path, got an "
        r"empty string",
    ),
    # ---------------------------------------------------------------- trajectory files and animations
    raises(
        "trajectory/truncated",
        lambda: load_trajectory(truncated(saved_trajectory)),
        V,
        r"t\.npz: not a pendjax trajectory file, or truncated",
    ),
    raises(
        "trajectory/unknown-plant-type",
        lambda: load_trajectory(wrong_plant_type()),
        V,
        r"t\.npz: unknown plant type 'Segway'",
    ),
    raises("trajectory/missing", lambda: load_trajectory(scratch() / "none.npz"), V, r"none\.npz: no such file"),
    raises(
        "trajectory/save-wrong-suffix",
        lambda: save_trajectory(scratch() / "t.npy", traj(), plant()),
        V,
        r"path must end in \.npz",
    ),
    raises(
        "trajectory/save-a-batch",
        lambda: save_trajectory(scratch() / "t.npz", traj(batch=2), plant()),
        V,
        r"traj: expected one rollout .* index a batch first",
    ),
    raises(
        "trajectory/save-a-plant-that-is-not-a-dataclass",
        lambda: save_trajectory(scratch() / "t.npz", traj(), object()),
        V,
        r"plant must be a dataclass plant",
    ),
    raises(
        "trajectory/save-label-not-a-string",
        lambda: save_trajectory(scratch() / "t.npz", traj(), plant(), 3),
        V,
        r"label must be a string, got int",
    ),
    accepts(
        "trajectory/round-trip",
        lambda: load_trajectory(saved_trajectory()),
        lambda r: r[2] == "x" and r[0].xs.shape == (3, 4) and r[1] == plant(),
    ),
    raises(
        "animate/duration-negative",
        lambda: animate_args(duration=-1.0),
        V,
        r"duration must be a positive number of seconds or None",
    ),
    raises("animate/dpi-zero", lambda: animate_args(dpi=0), V, r"dpi must be a positive integer, got 0"),
    raises("animate/label-not-a-string", lambda: animate_args(labels=[3]), V, r"labels\[0\] must be a string"),
    raises("animate/fps-float", lambda: animate_args(fps=2.5), V, r"fps must be a positive integer, got 2\.5"),
    raises("animate/speed-nan", lambda: animate_args(speed=float("nan")), V, r"speed must be positive, got nan"),
    raises(
        "animate/path-under-a-file",
        lambda: animate_args(path=a_file() / "a.gif"),
        RunFolderError,
        r"path: .*a_file is a file, not a folder",
    ),
    raises(
        "animate/plant-cannot-be-drawn",
        lambda: animate_args(plants=object()),
        V,
        r"plants\[0\]: object has no sketch\(x\) method",
    ),
    raises("animate/empty", lambda: animate_args(trajectories=[], labels=[]), V, r"trajectories is empty"),
]


def _binary():
    path = scratch() / "b.json"
    path.write_bytes(b"\xff\xfe\x00")
    return path
