"""The tuning loop: any optax transformation on smooth rollouts, hard evaluation on held-out states, checkpoints."""

from __future__ import annotations

import dataclasses
import functools
import io as _io
import json
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple, cast

import jax
import jax.numpy as jnp
import numpy as np
import optax

from .. import distributed
from .._pytree import combine, filter_jit, is_trainable, partition
from ..sim.checks import positive_int
from ..storage import _atomic_write, run_lock, run_metadata, save_json
from .estimators import Analytic, BatchLoss
from .optimizers import default_optimizer
from .problem import Problem
from .step_control import StepControl

if TYPE_CHECKING:
    from .config import TuneConfig

__all__ = [
    "TuneResult",
    "StepInfo",
    "Schedule",
    "StepControl",
    "with_sharpness",
    "tune",
    "step_gradient",
    "default_optimizer",
    "CheckpointError",
]


class CheckpointError(ValueError):
    """A checkpoint is corrupt, or was written by a different problem or configuration."""


_EXTRA_ARGS: dict = {}


def _with_extra_args(optimizer):
    """``optax.with_extra_args_support``, wrapping each optimiser object once (the wrapper's ``update`` keys the
    compiled training step, so a fresh wrapper per run would compile it again)."""
    if isinstance(optimizer, optax.GradientTransformationExtraArgs):
        return optimizer
    entry = _EXTRA_ARGS.get(id(optimizer))
    if entry is None or entry[0] is not optimizer:
        if len(_EXTRA_ARGS) > 64:
            _EXTRA_ARGS.clear()
        entry = _EXTRA_ARGS[id(optimizer)] = (optimizer, optax.with_extra_args_support(optimizer))
    return entry[1]


def with_sharpness(family: Any, sharpness: float) -> Any:
    """``family`` with its smooth surrogates at ``sharpness``: ``family.with_sharpness(s)`` if it defines it,
    else a copy of a dataclass family with its ``sharpness`` field replaced."""
    if callable(getattr(family, "with_sharpness", None)):
        return family.with_sharpness(sharpness)
    if dataclasses.is_dataclass(family) and any(f.name == "sharpness" for f in dataclasses.fields(family)):
        # is_dataclass admits a dataclass type too; a family is an instance (replace raises TypeError otherwise).
        return dataclasses.replace(family, sharpness=float(sharpness))  # type: ignore[type-var]
    raise ValueError(
        f"{type(family).__name__} has no sharpness to schedule: give it a with_sharpness(s) method "
        "or a 'sharpness' dataclass field"
    )


@dataclasses.dataclass(frozen=True)
class Schedule:
    """Stages of a run: a horizon curriculum and a sharpness homotopy, each as ``((start_step, value), ...)``.

    From ``start_step`` on, the training rollouts use that horizon (s) and
    the family's smooth surrogates that sharpness; the held-out hard
    evaluation always uses the problem's full horizon. Either may be empty
    (the problem's own value throughout). Example: short to full horizon
    and soft to sharp, ``Schedule(horizon=((0, 2.0), (40, 5.0), (80, 10.0)),
    sharpness=((0, 5.0), (80, 50.0)))``.
    """

    horizon: tuple = ()
    sharpness: tuple = ()

    def __post_init__(self) -> None:
        for name in ("horizon", "sharpness"):
            stages = tuple((int(k), float(v)) for k, v in getattr(self, name))
            if stages and (stages[0][0] != 0 or any(b[0] <= a[0] for a, b in zip(stages, stages[1:]))):
                raise ValueError(
                    f"Schedule.{name}: stages must start at step 0 and have increasing steps, got {stages}"
                )
            if any(not v > 0 for _, v in stages):
                raise ValueError(f"Schedule.{name}: values must be positive, got {stages}")
            object.__setattr__(self, name, stages)

    def at(self, step: int) -> tuple:
        """``(horizon, sharpness)`` in force at ``step`` (``None``: the problem's own)."""

        def value(stages):
            current = None
            for start, v in stages:
                if step >= start:
                    current = v
            return current

        return value(self.horizon), value(self.sharpness)


class StepInfo(NamedTuple):
    """What a ``callback`` sees after each step."""

    step: int
    params: Any
    loss: float | None
    grad_norm: float | None
    accepted: bool
    record: dict


@dataclasses.dataclass
class TuneResult:
    """Tuned parameters, their physical values, the history and the held-out comparison.

    ``params`` are the best candidate on the validation draw with
    ``keep="best"`` (``best_step`` says which step they are from; 0 is the
    start), or the last parameters with ``keep="last"``.

    Attributes
    ----------
    improved : bool or None
        ``keep="best"``: whether the returned design is a step's rather than
        the start's (``False``: nothing better was found, and the start is
        returned). ``None`` with ``keep="last"``.
    n_diverged : int
        Divergences answered by the step control.
    events : list of str
        What the step control and the selection did, in words (the first
        step's scale, each divergence, why the start was returned).
    step_scale : float
        The factor on the optimiser's updates at the end of the run.
    stopped_early : bool
        The run stopped after too many divergences.
    """

    params: Any
    physical: dict
    history: list
    test: dict
    n_rejected: int
    problem: Problem
    config: Any = None
    best_step: int | None = None
    improved: bool | None = None
    n_diverged: int = 0
    events: list = dataclasses.field(default_factory=list)
    step_scale: float = 1.0
    stopped_early: bool = False

    @property
    def summary(self) -> str:
        """One paragraph: which parameters were returned and why, and what the step control did."""
        if self.improved is None:
            head = "The last parameters are returned (keep='last')."
        elif self.improved:
            head = f"The parameters of step {self.best_step}, the best on the validation draw, are returned."
        else:
            head = "No better design than the start was found: the start is returned."
        tail = f" {self.n_diverged} divergence(s) answered; {self.n_rejected} non-finite step(s) rejected."
        return head + tail + "".join(f" {e[0].upper()}{e[1:].rstrip('.')}." for e in self.events)

    def controller(self, smooth: bool = False) -> Any:
        """The tuned controller, hard (default) or smooth."""
        return self.problem.family.build(self.params, smooth)


# ------------------------------------------------------------------ checkpoints


def _leaves(tree):
    return [np.asarray(leaf) for leaf in jax.tree.leaves(tree)]


def save_checkpoint(path: Path, state: dict, identity: dict) -> None:
    """Atomically write the trainable parameters, optimiser state and loop state with the run's identity."""
    groups = {
        "p": _leaves(state["trainable"]),
        "o": _leaves(state["opt_state"]),
        "b": _leaves(state["best"]) if state["best"] is not None else [],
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
        "best_step": state["best_step"],
        "best_score": state["best_score"],
        "loop": loop,
        "counts": {k: len(v) for k, v in groups.items()},
        "metadata": run_metadata(),
    }
    buf = _io.BytesIO()
    arrays = {f"{g}{i}": a for g, leaves in groups.items() for i, a in enumerate(leaves)}
    np.savez(buf, meta=np.frombuffer(json.dumps(meta, default=float).encode(), dtype=np.uint8), **arrays)
    _atomic_write(path, buf.getvalue())


#: The optional trees of a checkpoint: group -> state key.
_OPTIONAL = {"b": "best", "bo": "best_opt", "a": "anchor", "ao": "anchor_opt"}

#: Step-control scalars a checkpoint carries, so that a resumed run decides as the uninterrupted one.
_LOOP_SCALARS = (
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


def load_checkpoint(path: Path, identity: dict, template: dict) -> dict:
    """Read a checkpoint; a corrupt file or one from another problem raises :class:`CheckpointError`."""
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

    loop = {k: template.get(k) for k in _LOOP_SCALARS}
    loop.update(stored_loop)
    return {
        "trainable": restore(template["trainable"], groups["p"]),
        "opt_state": restore(template["opt_state"], groups["o"]),
        "best": optional(template["trainable"], "b"),
        "best_opt": optional(template["opt_state"], "bo"),
        "anchor": optional(template["trainable"], "a"),
        "anchor_opt": optional(template["opt_state"], "ao"),
        "step": meta["step"],
        "n_rejected": meta["n_rejected"],
        "lr_scale": meta["lr_scale"],
        "history": meta["history"],
        "best_step": meta.get("best_step"),
        "best_score": meta.get("best_score"),
        **loop,
    }


# ------------------------------------------------------------------ the loop


def _step_batch(problem, static, step):
    """The training draw of ``step`` as a :class:`BatchLoss` of ``problem``, and the step's estimator key.

    With several processes (:mod:`pendjax.distributed`) the draw is laid
    over every device of every process, so XLA splits the rollouts and
    all-reduces the loss and gradient: each process holds the one-process
    values (to rounding) whatever the objective's aggregation or the
    estimator. With one process the draw is left as it is.
    """
    x0, plants = distributed.constrain_batch(problem.train_batch(step), problem.batch)
    key = jax.random.fold_in(jax.random.PRNGKey(problem.seed + 20_000), step)
    return BatchLoss(problem, static, x0, plants), key


@filter_jit
def _value_and_grad(problem, static, estimator, trainable, step):
    batch, key = _step_batch(problem, static, step)
    return estimator(batch, trainable, key)


@filter_jit
def _train_step(problem, static, estimator, update, trainable, opt_state, lr_scale, step):
    """One optimiser step on the training draw of ``step``; a non-finite loss or gradient leaves everything as it was.

    A module-level program with the problem as an argument: every tuning run
    of the same structure (shapes, horizon, dt, the kinds of its objects,
    the optimiser's ``update`` and the estimator) shares it, whatever its values.
    """
    batch, key = _step_batch(problem, static, step)
    loss, grads = estimator(batch, trainable, key)
    gnorm = optax.tree.norm(grads)
    ok = jnp.isfinite(loss) & jnp.isfinite(gnorm)
    updates, new_opt = update(grads, opt_state, trainable, value=loss, grad=grads, value_fn=batch.smooth)
    new = optax.apply_updates(trainable, jax.tree.map(lambda u: lr_scale * u, updates))
    kept = lambda a, b: jax.tree.map(lambda x, y: jnp.where(ok, x, y), a, b)  # noqa: E731
    return kept(new, trainable), kept(new_opt, opt_state), loss, gnorm, ok


def step_gradient(
    problem: Problem, step: int = 0, params: Any = None, gradient: Callable[..., Any] | None = None
) -> tuple[jax.Array, Any]:
    """The loss and gradient a tuning step sees: the training draw of ``step`` at ``params``.

    What :func:`tune` computes at that step before the optimiser update
    (without a :class:`Schedule`), with the same estimator and the same
    layout over processes; for checking a gradient, or one step of a
    multi-process run against a one-process run.

    Parameters
    ----------
    problem : Problem
    step : int
        Which training draw (``fold_in(seed, step)``).
    params : pytree, optional
        Default: ``problem.start``.
    gradient : estimator, optional
        Default :class:`~pendjax.tune.Analytic`.

    Returns
    -------
    (loss, grads)
        ``grads`` has the structure of the trainable part of ``params``.
    """
    if not isinstance(problem, Problem):
        raise ValueError(f"problem must be a pendjax.tune.Problem, got {type(problem).__name__}")
    if isinstance(step, bool) or not isinstance(step, (int, np.integer)) or step < 0:
        raise ValueError(f"step must be a non-negative integer, got {step!r}")
    estimator = Analytic() if gradient is None else gradient
    if not callable(estimator):
        raise ValueError(
            f"gradient must be an estimator (pendjax.tune.Analytic, RobustAggregate, "
            f"AntitheticSmoothing or a callable), got {type(estimator).__name__}"
        )
    trainable, static = partition(problem.start if params is None else params, is_trainable)
    return _value_and_grad(problem, static, estimator, trainable, step)


def _score(metrics: dict) -> list:
    """Validation score, lower is better: success first, then the hard objective (non-finite is worst)."""
    obj = metrics["objective_hard"]
    return [-metrics["success_rate"], obj if obj is not None and np.isfinite(obj) else float("inf")]


def _fmt(value) -> str:
    return "—" if value is None else f"{value:.4g}"


def _first_step(train_step, state, control: StepControl, loss0: float, at_one):
    """Try the first update at the step scales of ``control``; return the chosen ``(scale, outcome, text)``.

    ``outcome`` is the train step's output at that scale. The probe of a
    candidate is the same compiled step at scale 0 from the candidate's
    parameters on the first draw: its loss is the candidate's, so nothing new
    is compiled.
    """
    tried = []
    chosen = None
    for scale in control.first_scales():
        out = at_one if scale == 1.0 else train_step(state["trainable"], state["opt_state"], scale, 0)
        probe = float(train_step(out[0], out[1], 0.0, 0)[2])
        tried.append((scale, probe))
        if np.isfinite(probe) and probe < loss0:
            chosen = (scale, out)
            break
    if chosen is None:
        scale = tried[-1][0]
        chosen = (scale, train_step(state["trainable"], state["opt_state"], scale, 0))
        text = (
            f"first step: no step scale down to ×{scale:.3g} of the optimiser's lowered the first draw's loss "
            f"({loss0:.4g} → " + ", ".join(_fmt(p) for _, p in tried) + f"); the run goes on at ×{scale:.3g}"
        )
    elif len(tried) == 1:
        text = f"first step: the optimiser's step lowered the first draw's loss ({loss0:.4g} → {tried[0][1]:.4g})"
    else:
        raised = ", ".join(f"×{s:.3g} to {_fmt(p)}" for s, p in tried[:-1])
        text = (
            f"first step: the optimiser's step raised the first draw's loss from {loss0:.4g} ({raised}); "
            f"×{chosen[0]:.3g} lowered it to {tried[-1][1]:.4g}, and the run uses ×{chosen[0]:.3g}"
        )
    return chosen[0], chosen[1], text


def tune(
    problem: Problem | TuneConfig,
    optimizer: optax.GradientTransformation | None = None,
    *,
    steps: int = 150,
    out: Path | None = None,
    resume: bool = False,
    eval_every: int = 25,
    checkpoint_every: int = 25,
    keep: str = "best",
    validation_batch: int | None = None,
    gradient: Callable[..., Any] | None = None,
    schedule: Schedule | None = None,
    step_control: StepControl | None = StepControl(),
    callback: Callable[[StepInfo], bool | None] | None = None,
    progress: bool = True,
) -> TuneResult:
    """Tune ``problem.family`` by gradient descent on smooth rollouts; evaluate hard on held-out states.

    Each step draws ``problem.batch`` initial states (and plants) with
    ``fold_in(seed, step)``, rolls out the *smooth* controller, and takes an
    optax step. Every ``eval_every`` steps the *hard* controller is
    evaluated on the held-out test set and on a validation draw. A step whose
    loss or gradient is not finite is rejected, whatever the optimiser:
    parameters and optimiser state stay at the last good ones, later updates
    are scaled down by half, and the event is counted. With ``out``, a
    checkpoint is written atomically every ``checkpoint_every`` steps and at
    the end; ``resume=True`` continues from it to the same final parameters
    an uninterrupted run reaches.

    **Never worse than the start.** With ``keep="best"`` (the default) the
    start is evaluated on the validation draw before the first step and is a
    candidate like every evaluated step; the best candidate (success rate
    first, then the hard objective) is returned, and only if it is also no
    worse than the start on the held-out test set: otherwise the start is
    returned. ``TuneResult.improved`` and ``TuneResult.events`` say which
    (the test set decides only this one question, tuned or start).

    **Step control** (:class:`~pendjax.tune.StepControl`, on by default):
    the first update is tried at the optimiser's step size and at halvings,
    and the largest that lowers the first draw's loss sets the run's step
    scale; a loss that rises well above its best, a jump in the gradient norm
    or a falling validation sends the run back to its best parameters with
    smaller steps. Each event is stated in words in ``TuneResult.events``.
    ``step_control=None`` runs the optimiser as it is.

    With several processes (:func:`pendjax.distributed.initialize`; every
    process calls ``tune`` with the same arguments) each training draw is
    laid over every device of every process: each computes its part of the
    rollouts, the loss and gradient are reduced over all of them, and every
    process applies the same update, so the parameters stay identical and
    equal a one-process run's to rounding. The held-out evaluations are
    computed on every process alike.

    Parameters
    ----------
    problem : Problem or TuneConfig
        A :class:`~pendjax.tune.Problem`; a :class:`~pendjax.tune.TuneConfig`
        is turned into one (with its optimiser and loop settings).
    optimizer : optax.GradientTransformation, optional
        Any optax transformation, including those whose ``update`` takes
        ``value``, ``grad`` and ``value_fn`` (``optax.lbfgs``): they get the
        loss, its gradient and the loss function of the step's batch.
        Default: :func:`default_optimizer` for ``steps``.
    steps : int
        Optimiser steps.
    out : Path, optional
        Run folder (``checkpoint.npz``, ``history.json``), created if needed
        and locked for the run (:func:`pendjax.storage.run_lock`): a folder
        another live run is using, a file, or an unwritable path is an error
        before anything runs. With several processes only process 0 locks
        and writes it, and every process reads it on ``resume`` (so it must
        be on a shared filesystem).
    resume : bool
        Continue from ``out/checkpoint.npz``. Without it, an existing
        checkpoint there is an error (it is never overwritten silently).
    eval_every, checkpoint_every : int
        Hard held-out evaluation and checkpoint periods, in steps.
    keep : {"best", "last"}
        ``"best"``: the candidate best on the validation draw, the start
        included, guarded by the test set as above. ``"last"``: the last
        parameters, whatever they are worth.
    validation_batch : int, optional
        Size of the validation draw (default: ``problem.test_batch``).
    gradient : estimator, optional
        How a step's gradient is estimated (:mod:`pendjax.tune.estimators`):
        :class:`~pendjax.tune.Analytic` (default), :class:`~pendjax.tune.RobustAggregate`
        or :class:`~pendjax.tune.AntitheticSmoothing` (zeroth order), or any
        callable ``(batch, trainable, key) -> (loss, grad)``.
    schedule : Schedule, optional
        Horizon curriculum and sharpness homotopy (the history records the
        stage of every step, and each evaluation's smooth–hard gap at it).
        The loss-rise test restarts at each stage (the loss changes scale).
    step_control : StepControl or None
        First-step search and divergence handling (default: ``StepControl()``).
    callback : callable, optional
        Called with a :class:`StepInfo` after every step; returning ``True``
        stops the run (after a checkpoint, so it can be resumed). With
        several processes it runs on each, and the run stops when any
        process's call returns ``True``.
    progress : bool
        Show a tqdm progress bar.

    Returns
    -------
    TuneResult
    """
    from tqdm.auto import tqdm

    from .config import TuneConfig

    config = None
    if isinstance(problem, TuneConfig):
        config = problem.validate()  # cheap; building the problem (designs, traces) waits for the run folder
        optimizer = config.optimizer() if optimizer is None else optimizer
        steps, eval_every, checkpoint_every = config.steps, config.eval_every, config.checkpoint_every
    elif not isinstance(problem, Problem):
        raise ValueError(f"problem must be a pendjax.tune.Problem or TuneConfig, got {type(problem).__name__}")
    steps, eval_every, checkpoint_every = (
        positive_int(v, name)
        for name, v in (("steps", steps), ("eval_every", eval_every), ("checkpoint_every", checkpoint_every))
    )
    if keep not in ("last", "best"):
        raise ValueError(f"keep must be 'last' or 'best', got {keep!r}")
    if optimizer is not None and not (
        callable(getattr(optimizer, "init", None)) and callable(getattr(optimizer, "update", None))
    ):
        raise ValueError(f"optimizer must be an optax GradientTransformation, got {type(optimizer).__name__}")
    if schedule is not None and not isinstance(schedule, Schedule):
        raise ValueError(f"schedule must be a pendjax.tune.Schedule, got {type(schedule).__name__}")
    if step_control is not None and not isinstance(step_control, StepControl):
        raise ValueError(f"step_control must be a pendjax.tune.StepControl or None, got {type(step_control).__name__}")
    estimator: Any = Analytic() if gradient is None else gradient  # Any: its rollouts() is optional
    if not callable(estimator):
        raise ValueError(
            f"gradient must be an estimator (pendjax.tune.Analytic, RobustAggregate, "
            f"AntitheticSmoothing or a callable), got {type(estimator).__name__}"
        )
    if callback is not None and not callable(callback):
        raise ValueError(f"callback must be a function of a StepInfo (or None), got {type(callback).__name__}")
    if validation_batch is not None:
        validation_batch = positive_int(validation_batch, "validation_batch")
    if not isinstance(resume, (bool, np.bool_)):
        raise ValueError(f"resume must be True or False, got {resume!r}")
    if resume and out is None:
        raise CheckpointError("resume needs the run folder (out)")
    # The folder is checked and locked before anything runs: a file, an unwritable path or another live run
    # there is an error now, not after training (and two runs never write into one folder).
    # With several processes only process 0 locks and writes; the others read the same folder on resume (it
    # must be on a filesystem they all see).
    several = jax.process_count() > 1
    primary = not several or distributed.is_primary()
    lock = run_lock(out, "out") if out is not None and primary else None
    out = lock.folder if lock is not None else (Path(out) if out is not None else None)
    try:
        ckpt = out / "checkpoint.npz" if out is not None else None
        if ckpt is not None and ckpt.exists() and not resume:
            raise CheckpointError(
                f"{ckpt} exists: pass resume=True (pendjax tune --resume {out}) or choose another folder"
            )
        # resume without a run folder was refused above: with resume, ckpt is a Path.
        if resume and not cast(Path, ckpt).exists():
            raise CheckpointError(f"{ckpt}: no checkpoint to resume from")
        if config is not None:
            problem = config.problem()
        problem = cast(Problem, problem)  # a TuneConfig was turned into its Problem just above

        opt = _with_extra_args(optimizer if optimizer is not None else default_optimizer(steps))
        trainable0, static = partition(problem.start, is_trainable)
        identity = {
            "problem": problem.fingerprint(),
            "steps": steps,
            "eval_every": eval_every,
            "keep": keep,
            "validation_batch": validation_batch,
            "gradient": repr(estimator),
            "schedule": repr(schedule),
            "step_control": repr(step_control),
            "config": config.to_dict() if config is not None else None,
        }
        opt_state0 = opt.init(trainable0)
        state = {
            "trainable": trainable0,
            "opt_state": opt_state0,
            "step": 0,
            "n_rejected": 0,
            "lr_scale": 1.0,
            "history": [],
            "best": None,
            "best_opt": None,
            "best_step": None,
            "best_score": None,
            "anchor": trainable0,
            "anchor_opt": opt_state0,
            "anchor_loss": None,
            "anchor_step": 0,
            "best_median": None,
            "since": 0,
            "n_diverged": 0,
            "events": [],
            "start_score": None,
            "stage": None,
            "stopped_early": False,
        }
        if resume:
            state = load_checkpoint(cast(Path, ckpt), identity, state)
        if several:
            from jax.experimental import multihost_utils

            seen = np.asarray(multihost_utils.process_allgather(np.asarray(state["step"])))
            if np.any(seen != seen[0]):
                raise CheckpointError(
                    f"{ckpt}: the processes resume from different steps {seen.tolist()}; the run "
                    "folder must be on a filesystem every process sees"
                )

        def stage_problem(step):
            """The problem the training step of ``step`` sees: the schedule's horizon and sharpness."""
            if schedule is None:
                return problem, (None, None)
            horizon, sharpness = schedule.at(step)
            changes = {}
            if horizon is not None:
                changes["horizon"] = horizon
            if sharpness is not None:
                changes["family"] = with_sharpness(problem.family, sharpness)
            return (dataclasses.replace(problem, **changes) if changes else problem), (horizon, sharpness)

        def make_step(stage):
            return functools.partial(_train_step, stage, static, estimator, opt.update)

        steps_by_stage: dict = {}
        per_step_rollouts = (
            estimator.rollouts(problem.batch) if callable(getattr(estimator, "rollouts", None)) else None
        )

        x_test, plants_test = problem.test_set()
        validate = keep == "best" or step_control is not None
        x_val, plants_val = problem.validation_set(validation_batch) if validate else (None, None)
        if validate and not np.all(np.isfinite(np.asarray(x_val))):
            raise ValueError(
                "initial_states: the validation draw (Problem.validation_set) holds non-finite states; "
                "the sampler must return finite initial states (or run with keep='last' and "
                "step_control=None, which validate nothing)"
            )

        def hard_eval(trainable, x0, plants, family=None):
            return problem.evaluate_params(combine(trainable, static), x0, plants, family)

        def val_score(trainable):
            return problem.score_params(combine(trainable, static), x_val, plants_val)

        def final_stage(step):
            """No schedule, or its last stage: only then is the full-horizon hard validation a fair judge of a step
            (a curriculum's short or soft stages are expected to look worse there)."""
            return schedule is None or schedule.at(step) == schedule.at(steps - 1)

        def diverged(reason, to_best=False):
            """Back to the best parameters with a smaller step scale; the event in words."""
            back, back_opt, back_step = (
                (state["best"], state["best_opt"], state["best_step"])
                if to_best
                else (state["anchor"], state["anchor_opt"], state["anchor_step"])
            )
            state["n_diverged"] += 1
            state["lr_scale"] *= step_control.shrink
            state.update(trainable=back, opt_state=back_opt, since=state["step"], best_median=None)
            text = (
                f"step {state['step']}: {reason}; back to the parameters of step {back_step} with the step "
                f"scale ×{state['lr_scale']:.3g}"
            )
            state["events"].append(text)
            return text

        if validate and state["start_score"] is None:
            # The start is a candidate: evaluated before any step, on the same validation draw as every step.
            start_val = val_score(trainable0)
            state.update(
                start_score=_score(start_val),
                best=trainable0,
                best_opt=opt_state0,
                best_step=0,
                best_score=_score(start_val),
            )

        bar = tqdm(
            total=steps,
            initial=state["step"],
            disable=not progress or not primary,
            desc=f"tune {problem.describe()}",
            dynamic_ncols=True,
        )
        last_test, last_test_step = None, None
        try:
            while state["step"] < steps and not state["stopped_early"]:
                step = state["step"]
                stage, (horizon, sharpness) = stage_problem(step)
                key = (horizon, sharpness)
                if key not in steps_by_stage:
                    steps_by_stage[key] = make_step(stage)
                if step_control is not None and list(key) != state["stage"]:
                    if state["stage"] is not None:
                        # A new stage changes the loss's scale: the rise test starts again from here.
                        state.update(since=step, best_median=None, anchor_loss=None)
                    state["stage"] = list(key)
                train_step = steps_by_stage[key]
                before, before_opt = state["trainable"], state["opt_state"]
                outcome = train_step(before, before_opt, state["lr_scale"], step)
                loss0 = float(outcome[2])
                if step == 0 and step_control is not None and step_control.first_step_tries > 1 and bool(outcome[4]):
                    scale, outcome, text = _first_step(train_step, state, step_control, loss0, outcome)
                    state["lr_scale"] *= scale
                    state["events"].append(text)
                trainable, opt_state, loss, gnorm, ok = outcome
                ok = bool(ok)
                loss, gnorm = float(loss), float(gnorm)
                record = {
                    "step": step + 1,
                    "loss": loss if np.isfinite(loss) else None,
                    "grad_norm": gnorm if np.isfinite(gnorm) else None,
                    "accepted": ok,
                }
                event = None
                if not ok:
                    state["n_rejected"] += 1
                    state["lr_scale"] *= 0.5
                    state.update(step=step + 1)
                elif step_control is not None and step_control.gradient_jumped(gnorm, state["history"], state["since"]):
                    record["accepted"] = False
                    state.update(step=step + 1)
                    event = diverged(
                        f"the gradient norm jumped to {gnorm:.3g}, over {step_control.grad_jump:g}× its "
                        "recent median (the step was not applied)"
                    )
                else:
                    if state["anchor_loss"] is None or loss < state["anchor_loss"]:
                        # The parameters at which the lowest loss was seen, with the optimiser state they had then.
                        state.update(anchor=before, anchor_opt=before_opt, anchor_loss=loss, anchor_step=step)
                    state.update(trainable=trainable, opt_state=opt_state, step=step + 1)
                if per_step_rollouts is not None:
                    record["rollouts"] = per_step_rollouts * (step + 1)
                if schedule is not None:
                    record["horizon"] = stage.horizon
                    record["sharpness"] = getattr(stage.family, "sharpness", None)
                state["history"].append(record)
                if step_control is not None and event is None and record["accepted"]:
                    median = step_control.window_median(state["history"], state["since"])
                    if step_control.loss_rose(median, state["best_median"]):
                        event = diverged(
                            f"the loss rose to a median of {median:.4g} over the last "
                            f"{step_control.window} steps, over {1 + step_control.rise:g}× its best "
                            f"{state['best_median']:.4g}"
                        )
                    elif median is not None and (state["best_median"] is None or median < state["best_median"]):
                        state["best_median"] = median
                if (step + 1) % eval_every == 0 or step + 1 == steps:
                    last_test = hard_eval(state["trainable"], x_test, plants_test, stage.family)
                    last_test_step = step + 1
                    record["test"] = last_test
                    if validate:
                        val = val_score(state["trainable"])
                        record["validation"] = val
                        score = _score(val)
                        if state["best_score"] is None or score < state["best_score"]:
                            state.update(
                                best=state["trainable"],
                                best_opt=state["opt_state"],
                                best_step=step + 1,
                                best_score=score,
                            )
                        elif (
                            step_control is not None
                            and event is None
                            and final_stage(step)
                            and step_control.validation_fell(score, state["best_score"])
                        ):
                            event = diverged(
                                f"the hard validation fell to success {100 * val['success_rate']:.0f} % "
                                f"and objective {_fmt(val['objective_hard'])} (best: step "
                                f"{state['best_step']}, {100 * -state['best_score'][0]:.0f} % and "
                                f"{state['best_score'][1]:.4g})",
                                to_best=True,
                            )
                if event is not None:
                    record["event"] = event
                    if last_test_step == step + 1:
                        last_test_step = None  # taken before the revert: not the parameters the run goes on with
                bar.update(1)
                bar.set_postfix(
                    loss=f"{loss:.4g}",
                    gnorm=f"{gnorm:.2g}",
                    test=f"{last_test['objective_hard']:.4g}" if last_test else "-",
                    scale=f"{state['lr_scale']:.3g}",
                    diverged=state["n_diverged"],
                    rejected=state["n_rejected"],
                )
                stop = (
                    bool(
                        callback(
                            StepInfo(
                                step + 1,
                                combine(state["trainable"], static),
                                record["loss"],
                                record["grad_norm"],
                                record["accepted"],
                                record,
                            )
                        )
                    )
                    if callback is not None
                    else False
                )
                if callback is not None and several:
                    stop = distributed.any_process(stop)  # all processes stop together, or the others would hang
                if (
                    step_control is not None
                    and state["n_diverged"] > step_control.max_divergences
                    and state["step"] < steps
                ):
                    state["events"].append(
                        f"step {state['step']}: stopped after {state['n_diverged']} divergences "
                        f"(step scale ×{state['lr_scale']:.3g}): smaller steps do not help here; "
                        "look at pendjax.tune.diagnose"
                    )
                    stop = state["stopped_early"] = True
                if primary and ckpt is not None and ((step + 1) % checkpoint_every == 0 or step + 1 == steps or stop):
                    save_checkpoint(ckpt, state, identity)
                    save_json(cast(Path, out) / "history.json", state["history"])  # ckpt is in out
                if stop:
                    break
        finally:
            bar.close()
        final, test, improved, final_step = state["trainable"], None, None, state["step"]
        if keep == "best" and state["best"] is not None:
            final, final_step = state["best"], state["best_step"]
            improved = final_step != 0
            if not improved:
                state["events"].append("no step beat the start on the hard validation draw: the start is returned")
            else:
                # last_test_step is set with last_test: at final_step (an int) last_test holds that step's metrics.
                test = cast(dict, last_test) if last_test_step == final_step else hard_eval(final, x_test, plants_test)
                start_test = hard_eval(trainable0, x_test, plants_test)
                if _score(test) > _score(start_test):
                    state["events"].append(
                        f"step {final_step}, the best on the validation draw, is worse than the start on the held-out "
                        f"test set (success {100 * test['success_rate']:.0f} % vs {100 * start_test['success_rate']:.0f} %, "
                        f"objective {_fmt(test['objective_hard'])} vs {_fmt(start_test['objective_hard'])}): the start "
                        "is returned"
                    )
                    final, final_step, test, improved = trainable0, 0, start_test, False
        params = combine(final, static)
        if test is None:
            fresh = last_test is not None and last_test_step == state["step"] and final_step == state["step"]
            test = cast(dict, last_test) if fresh else hard_eval(final, x_test, plants_test)  # fresh: not None
        physical = problem.family.physical(params) if callable(getattr(problem.family, "physical", None)) else {}
        return TuneResult(
            params=params,
            physical=physical,
            history=state["history"],
            test=test,
            n_rejected=state["n_rejected"],
            problem=problem,
            config=config,
            best_step=final_step if keep == "best" else None,
            improved=improved,
            n_diverged=state["n_diverged"],
            events=list(state["events"]),
            step_scale=state["lr_scale"],
            stopped_early=bool(state["stopped_early"]),
        )
    finally:
        if lock is not None:
            lock.release()
