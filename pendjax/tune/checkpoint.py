"""A tuning run's state and its checkpoints: what a resumed run needs to decide as the uninterrupted one.

:class:`TrainState` is the whole state of the loop: the trainable
parameters and the optimiser state (pytrees), the best and the anchor
candidates the step control goes back to, and the loop's counters, history
and events. :class:`Checkpointer` owns the run folder (locked for the run),
writes the state atomically with the run's identity, and restores it only
into a run of the same identity.
"""

from __future__ import annotations

import dataclasses
import io as _io
import json
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from .. import distributed
from .._pytree import register_fields
from ..storage import _atomic_write, run_lock, run_metadata, save_json

__all__ = [
    "CheckpointError",
    "TrainState",
    "Checkpointer",
    "save_checkpoint",
    "load_checkpoint",
    "read_checkpoint_meta",
]


class CheckpointError(ValueError):
    """A checkpoint is corrupt, or was written by a different problem or configuration."""


#: The loop's bookkeeping: plain values (JSON in a checkpoint), the structure of a :class:`TrainState`.
_LOOP_FIELDS = (
    "step",
    "n_rejected",
    "lr_scale",
    "history",
    "best_step",
    "best_score",
    "anchor_loss",
    "anchor_step",
    "best_median",
    "since",
    "n_diverged",
    "events",
    "start_score",
    "stage",
    "stopped_early",
)


@register_fields(meta=_LOOP_FIELDS)
@dataclasses.dataclass(frozen=True)
class TrainState:
    """The state of a tuning run: parameter pytrees as children, the loop's bookkeeping as structure.

    Attributes
    ----------
    trainable, opt_state : pytree
        The trainable parameters (``partition(params, is_trainable)[0]``)
        and the optimiser state.
    best, best_opt : pytree or None
        The candidate best on the validation draw, and its optimiser state.
    anchor, anchor_opt : pytree or None
        The parameters at which the lowest training loss was seen (where a
        divergence goes back to).
    step, n_rejected, lr_scale
        Steps taken, non-finite steps rejected, the factor on the
        optimiser's updates.
    history, events : list
        A record per step, and what the step control did in words; both grow
        in place as the run goes.
    best_step, best_score, anchor_loss, anchor_step, best_median, since, n_diverged, start_score, stage, stopped_early
        The step control's and the selection's bookkeeping.
    """

    trainable: Any
    opt_state: Any
    best: Any = None
    best_opt: Any = None
    anchor: Any = None
    anchor_opt: Any = None
    step: int = 0
    n_rejected: int = 0
    lr_scale: float = 1.0
    history: list = dataclasses.field(default_factory=list)
    best_step: int | None = None
    best_score: list | None = None
    anchor_loss: float | None = None
    anchor_step: int = 0
    best_median: float | None = None
    since: int = 0
    n_diverged: int = 0
    events: list = dataclasses.field(default_factory=list)
    start_score: list | None = None
    stage: list | None = None
    stopped_early: bool = False

    @classmethod
    def start(cls, trainable: Any, opt_state: Any) -> TrainState:
        """The state before the first step: the start is its own anchor."""
        return cls(trainable, opt_state, anchor=trainable, anchor_opt=opt_state)

    def replace(self, **changes: Any) -> TrainState:
        """A copy with ``changes``."""
        return dataclasses.replace(self, **changes)


# ------------------------------------------------------------------ the file format


def _leaves(tree):
    return [np.asarray(leaf) for leaf in jax.tree.leaves(tree)]


#: The optional trees of a checkpoint: group -> state field.
_OPTIONAL = {"b": "best", "bo": "best_opt", "a": "anchor", "ao": "anchor_opt"}

#: The fields a checkpoint keeps under keys of their own (from before the loop's scalars were grouped).
_OWN_KEYS = ("step", "n_rejected", "lr_scale", "history", "best_step", "best_score")

#: Step-control scalars a checkpoint carries under "loop": the rest of the bookkeeping.
_LOOP_SCALARS = tuple(f for f in _LOOP_FIELDS if f not in _OWN_KEYS)


def _as_dict(state: TrainState | dict) -> dict:
    return (
        {f.name: getattr(state, f.name) for f in dataclasses.fields(state)} if isinstance(state, TrainState) else state
    )


def save_checkpoint(path: Path, state: TrainState | dict, identity: dict) -> None:
    """Atomically write the trainable parameters, optimiser state and loop state with the run's identity."""
    state = _as_dict(state)
    groups = {
        "p": _leaves(state["trainable"]),
        "o": _leaves(state["opt_state"]),
        "b": _leaves(state["best"]) if state.get("best") is not None else [],
        "bo": _leaves(state["best_opt"]) if state.get("best_opt") is not None else [],
        "a": _leaves(state["anchor"]) if state.get("anchor") is not None else [],
        "ao": _leaves(state["anchor_opt"]) if state.get("anchor_opt") is not None else [],
    }
    loop = {k: state.get(k) for k in _LOOP_SCALARS}
    # Which optional trees exist (one with no leaves, an sgd state say, is still a tree to restore).
    loop["present"] = [g for g, key in _OPTIONAL.items() if state.get(key) is not None]
    meta = {
        "identity": identity,
        "step": state["step"],
        "n_rejected": state["n_rejected"],
        "lr_scale": state["lr_scale"],
        "history": state["history"],
        "best_step": state.get("best_step"),
        "best_score": state.get("best_score"),
        "loop": loop,
        "counts": {k: len(v) for k, v in groups.items()},
        "metadata": run_metadata(),
    }
    buf = _io.BytesIO()
    arrays = {f"{g}{i}": a for g, leaves in groups.items() for i, a in enumerate(leaves)}
    np.savez(buf, meta=np.frombuffer(json.dumps(meta, default=float).encode(), dtype=np.uint8), **arrays)
    _atomic_write(path, buf.getvalue())


def read_checkpoint_meta(path: Path) -> dict:
    """The metadata of a checkpoint (config, step, history); a clear :class:`CheckpointError` if it is not one."""
    try:
        with np.load(path) as data:
            return json.loads(bytes(data["meta"]).decode())
    except FileNotFoundError:
        raise CheckpointError(f"{path}: no checkpoint to resume from") from None
    except Exception as e:  # zipfile, json, missing keys: all mean the file is not a checkpoint we wrote
        raise CheckpointError(f"{path}: corrupt checkpoint ({type(e).__name__}: {e}); it was left untouched") from None


def _identity_diff(stored: dict, current: dict) -> list:
    diff = []
    for key in sorted(set(stored) | set(current)):
        a, b = stored.get(key), current.get(key)
        if isinstance(a, dict) and isinstance(b, dict):
            diff += _identity_diff(a, b)
        elif a != b:
            diff.append(key)
    return diff


def load_checkpoint(path: Path, identity: dict, template: TrainState) -> TrainState:
    """Read a checkpoint into the structure of ``template``; a corrupt file or one from another run raises
    :class:`CheckpointError`."""
    meta = read_checkpoint_meta(path)
    try:
        with np.load(path) as data:
            groups = {g: [data[f"{g}{i}"] for i in range(n)] for g, n in meta["counts"].items()}
    except Exception as e:
        raise CheckpointError(f"{path}: corrupt checkpoint ({type(e).__name__}: {e}); it was left untouched") from None
    diff = _identity_diff(json.loads(json.dumps(meta["identity"])), json.loads(json.dumps(identity, default=float)))
    if diff:
        raise CheckpointError(
            f"{path}: written by a different configuration (differs in {diff}); "
            "resume with the same problem and settings, or start a new run in another folder"
        )

    def restore(tree, leaves):
        treedef = jax.tree.structure(tree)
        if treedef.num_leaves != len(leaves):
            raise CheckpointError(f"{path}: parameter or optimiser structure does not match this problem")
        return treedef.unflatten([jnp.asarray(a) for a in leaves])

    stored_loop = dict(meta.get("loop", {}))
    present = stored_loop.pop("present", [g for g in _OPTIONAL if groups.get(g)])

    def optional(tree, group):
        return restore(tree, groups.get(group, [])) if group in present else None

    loop = {k: getattr(template, k) for k in _LOOP_SCALARS}
    loop.update(stored_loop)
    return TrainState(
        trainable=restore(template.trainable, groups["p"]),
        opt_state=restore(template.opt_state, groups["o"]),
        best=optional(template.trainable, "b"),
        best_opt=optional(template.opt_state, "bo"),
        anchor=optional(template.trainable, "a"),
        anchor_opt=optional(template.opt_state, "ao"),
        step=meta["step"],
        n_rejected=meta["n_rejected"],
        lr_scale=meta["lr_scale"],
        history=meta["history"],
        best_step=meta.get("best_step"),
        best_score=meta.get("best_score"),
        **loop,
    )


# ------------------------------------------------------------------ the run folder


class Checkpointer:
    """The run folder of a tuning run: locked for the run, ``checkpoint.npz`` and ``history.json`` in it.

    With several processes only process 0 locks and writes; the others
    read the same folder on ``resume`` (it must be on a filesystem they all
    see). A checkpoint already in the folder without ``resume`` is an error
    (never overwritten silently), as is ``resume`` without one. Use as a
    context manager: the lock is released on exit, however the run ends.

    Parameters
    ----------
    out : path or None
        The run folder (created if needed); ``None``: nothing is written.
    resume : bool
        Continue from the folder's checkpoint.
    identity : dict
        What must match for a checkpoint to be resumed (problem fingerprint,
        settings), written with every checkpoint.
    every : int
        Checkpoint period in steps (and at the last step, and on a stop).
    """

    def __init__(self, out: Any, resume: bool, identity: dict, every: int) -> None:
        if resume and out is None:
            raise CheckpointError("resume needs the run folder (out)")
        self.primary = jax.process_count() == 1 or distributed.is_primary()
        self.identity = identity
        self.every = every
        self.resume = resume
        # The folder is checked and locked before anything runs: a file, an unwritable path or another live run
        # there is an error now, not after training (and two runs never write into one folder).
        self._lock = run_lock(out, "out") if out is not None and self.primary else None
        self.folder: Path | None = (
            self._lock.folder if self._lock is not None else (Path(out) if out is not None else None)
        )
        self.path = self.folder / "checkpoint.npz" if self.folder is not None else None
        try:
            if self.path is not None and self.path.exists() and not resume:
                raise CheckpointError(
                    f"{self.path} exists: pass resume=True (pendjax tune --resume {self.folder}) or choose another folder"
                )
            if resume and not (self.path is not None and self.path.exists()):
                raise CheckpointError(f"{self.path}: no checkpoint to resume from")
        except BaseException:
            self.close()
            raise

    def restore(self, template: TrainState) -> TrainState:
        """The checkpoint's state with ``resume`` (checked to be this run's), else ``template``; with several
        processes, a CheckpointError unless they all resume from the same step."""
        state = load_checkpoint(self.path, self.identity, template) if self.resume and self.path else template
        if jax.process_count() > 1:
            from jax.experimental import multihost_utils

            seen = np.asarray(multihost_utils.process_allgather(np.asarray(state.step)))
            if np.any(seen != seen[0]):
                raise CheckpointError(
                    f"{self.path}: the processes resume from different steps {seen.tolist()}; the run "
                    "folder must be on a filesystem every process sees"
                )
        return state

    def save(self, state: TrainState, last: bool = False) -> None:
        """Write the checkpoint and the history if ``state.step`` is on the period, or ``last`` (a final step, a stop)."""
        if not self.primary or self.path is None or not (last or state.step % self.every == 0):
            return
        save_checkpoint(self.path, state, self.identity)
        save_json(self.path.parent / "history.json", state.history)

    def close(self) -> None:
        """Release the run folder's lock."""
        if self._lock is not None:
            self._lock.release()
            self._lock = None

    def __enter__(self) -> Checkpointer:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
