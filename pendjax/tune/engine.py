"""The tuning loop: any optax transformation on smooth rollouts, hard evaluation on held-out states, checkpoints."""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple, cast

import jax
import jax.numpy as jnp
import numpy as np
import optax

from .. import actuators, distributed
from .._pytree import combine, filter_jit, is_trainable, partition
from ..actuators import sharpness_of
from ..validation import positive_int
from .checkpoint import (  # save/load/read_checkpoint_meta: importable from here as before
    Checkpointer,
    CheckpointError,
    TrainState,
)
from .config import RunSettings, TuneConfig
from .estimators import Analytic, BatchLoss
from .evaluator import Evaluator
from .evaluator import score as _score
from .optimizers import default_optimizer
from .problem import Problem, _digest
from .step_control import StepControl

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
    "StepBuilder",
    "TrainState",
    "Checkpointer",
    "Evaluator",
]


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
    """``family`` with its smooth surrogates at ``sharpness``.

    ``family.with_sharpness(s)`` if it defines it; else every smooth
    :class:`~pendjax.actuators.Surrogate` in it (its ``limit``, its
    ``smoothing``) at ``s`` (:func:`pendjax.actuators.with_sharpness`); else
    a copy of a dataclass family with its ``sharpness`` field replaced.
    """
    if callable(getattr(family, "with_sharpness", None)):
        return family.with_sharpness(sharpness)
    has_field = dataclasses.is_dataclass(family) and any(f.name == "sharpness" for f in dataclasses.fields(family))
    if has_field:
        # is_dataclass is also true of a dataclass type; a family here is an instance.
        family = dataclasses.replace(family, sharpness=sharpness)  # type: ignore[type-var]
    if sharpness_of(family) is not None:
        return actuators.with_sharpness(family, sharpness)
    if has_field:
        return family
    raise ValueError(
        f"{type(family).__name__} has no sharpness to schedule: give it smooth surrogates "
        "(pendjax.actuators: SoftplusClip, Smooth, ...), a with_sharpness(s) method or a 'sharpness' dataclass field"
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


def _fmt(value) -> str:
    return "—" if value is None else f"{value:.4g}"


def _on_one_device(tree: Any) -> Any:
    """``tree`` as uncommitted arrays on the default device, in a one-process run (else as it is).

    A step whose rollouts are laid over several local devices returns the
    parameters replicated over them; fed back as they come, the next step's
    inputs would differ in sharding from the first step's, and XLA would
    compile the same training program again (and each evaluation program).
    Uncommitted (not pinned to one device, which a step sharded over several
    would refuse), they are what the first step was given. The parameters and
    the optimiser state are small: the copy costs microseconds.
    """
    if jax.process_count() > 1:
        return tree
    return jax.device_put(
        jax.device_get(tree)
    )  # no device named: uncommitted, and no program (jnp.asarray compiles one)


def _first_step(train_step, state: TrainState, control: StepControl, loss0: float, at_one):
    """Try the first update at the step scales of ``control``; return the chosen ``(scale, outcome, text)``.

    ``outcome`` is the train step's output at that scale. The probe of a
    candidate is the same compiled step at scale 0 from the candidate's
    parameters on the first draw: its loss is the candidate's, so nothing new
    is compiled.
    """
    tried = []
    chosen = None
    for scale in control.first_scales():
        out = at_one if scale == 1.0 else _on_one_device(train_step(state.trainable, state.opt_state, scale, 0))
        probe = float(train_step(out[0], out[1], 0.0, 0)[2])
        tried.append((scale, probe))
        if np.isfinite(probe) and probe < loss0:
            chosen = (scale, out)
            break
    if chosen is None:
        scale = tried[-1][0]
        chosen = (scale, _on_one_device(train_step(state.trainable, state.opt_state, scale, 0)))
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


class StepBuilder:
    """The compiled training step of each stage of a run (a :class:`Schedule`'s horizon and sharpness).

    ``builder(step) -> (stage_problem, key, train_step)``: the problem the
    step sees (the schedule's horizon and the family at its sharpness), the
    stage's key ``(horizon, sharpness)`` (``None`` where the problem's own)
    and ``train_step(trainable, opt_state, lr_scale, step) -> (trainable,
    opt_state, loss, grad_norm, ok)``. Every stage shares the module-level
    program of its structure: a sharpness is a value, so a homotopy's
    stages compile once.
    """

    def __init__(self, problem: Problem, static: Any, estimator: Any, update: Any, schedule: Schedule | None) -> None:
        self.problem, self.static, self.estimator, self.update, self.schedule = (
            problem,
            static,
            estimator,
            update,
            schedule,
        )
        self._steps: dict = {}

    def stage(self, step: int) -> tuple[Problem, tuple]:
        """The problem the training step of ``step`` sees, and the stage's key."""
        if self.schedule is None:
            return self.problem, (None, None)
        horizon, sharpness = self.schedule.at(step)
        changes: dict[str, Any] = {}
        if horizon is not None:
            changes["horizon"] = horizon
        if sharpness is not None:
            changes["family"] = with_sharpness(self.problem.family, sharpness)
        return (dataclasses.replace(self.problem, **changes) if changes else self.problem), (horizon, sharpness)

    def __call__(self, step: int) -> tuple[Problem, tuple, Callable[..., Any]]:
        stage, key = self.stage(step)
        if key not in self._steps:
            self._steps[key] = functools.partial(_train_step, stage, self.static, self.estimator, self.update)
        return stage, key, self._steps[key]


def tune(
    problem: Problem | TuneConfig,
    optimizer: optax.GradientTransformation | None = None,
    *,
    steps: int = RunSettings().steps,
    out: Path | None = None,
    resume: bool = False,
    eval_every: int = RunSettings().eval_every,
    checkpoint_every: int = RunSettings().checkpoint_every,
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

    config = None
    if isinstance(problem, TuneConfig):
        config = problem.validate()  # cheap; building the problem (designs, traces) waits for the run folder
        settings = config.run_settings()
        optimizer = config.optimizer() if optimizer is None else optimizer
        steps, eval_every, checkpoint_every = settings.steps, settings.eval_every, settings.checkpoint_every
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
    several = jax.process_count() > 1
    # The identity needs the problem's fingerprint, the folder's checks must come before the problem is built
    # (a TuneConfig's designs and traces): the Checkpointer is made with the identity filled in afterwards.
    identity: dict = {}
    with Checkpointer(out, bool(resume), identity, checkpoint_every) as checkpointer:
        if config is not None:
            problem = config.problem()
        problem = cast(Problem, problem)  # a TuneConfig was turned into its Problem just above
        opt = _with_extra_args(optimizer if optimizer is not None else default_optimizer(steps))
        trainable0, static = partition(problem.start, is_trainable)
        identity.update(
            {
                "problem": problem.fingerprint(),
                "steps": steps,
                "eval_every": eval_every,
                "keep": keep,
                "validation_batch": validation_batch,
                # Digests, not reprs: a user's function in an estimator has a new address in every process.
                "gradient": _digest(estimator),
                "schedule": repr(schedule),
                "step_control": repr(step_control),
                "config": config.to_dict() if config is not None else None,
            }
        )
        trainable0 = _on_one_device(trainable0)
        opt_state0 = _on_one_device(opt.init(trainable0))
        state = checkpointer.restore(TrainState.start(trainable0, opt_state0))
        state = state.replace(trainable=_on_one_device(state.trainable), opt_state=_on_one_device(state.opt_state))
        stepper = StepBuilder(problem, static, estimator, opt.update, schedule)
        per_step_rollouts = (
            estimator.rollouts(problem.batch) if callable(getattr(estimator, "rollouts", None)) else None
        )
        validate = keep == "best" or step_control is not None
        evaluator = Evaluator(problem, static, validate, validation_batch)

        def final_stage(step):
            """No schedule, or its last stage: only then is the full-horizon hard validation a fair judge of a step
            (a curriculum's short or soft stages are expected to look worse there)."""
            return schedule is None or schedule.at(step) == schedule.at(steps - 1)

        def diverged(state, reason, to_best=False):
            """Back to the best parameters with a smaller step scale; the new state and the event in words."""
            back, back_opt, back_step = (
                (state.best, state.best_opt, state.best_step)
                if to_best
                else (state.anchor, state.anchor_opt, state.anchor_step)
            )
            lr_scale = state.lr_scale * step_control.shrink
            state = state.replace(
                n_diverged=state.n_diverged + 1,
                lr_scale=lr_scale,
                trainable=back,
                opt_state=back_opt,
                since=state.step,
                best_median=None,
            )
            text = f"step {state.step}: {reason}; back to the parameters of step {back_step} with the step scale ×{lr_scale:.3g}"
            state.events.append(text)
            return state, text

        if validate and state.start_score is None:
            # The start is a candidate: evaluated before any step, on the same validation draw as every step.
            start_score = _score(evaluator.validation(trainable0))
            state = state.replace(
                start_score=start_score, best=trainable0, best_opt=opt_state0, best_step=0, best_score=start_score
            )

        bar = tqdm(
            total=steps,
            initial=state.step,
            disable=not progress or not checkpointer.primary,
            desc=f"tune {problem.describe()}",
            dynamic_ncols=True,
        )
        last_test, last_test_step = None, None
        try:
            while state.step < steps and not state.stopped_early:
                step = state.step
                stage, key, train_step = stepper(step)
                if step_control is not None and list(key) != state.stage:
                    if state.stage is not None:
                        # A new stage changes the loss's scale: the rise test starts again from here.
                        state = state.replace(since=step, best_median=None, anchor_loss=None)
                    state = state.replace(stage=list(key))
                before, before_opt = state.trainable, state.opt_state
                outcome = _on_one_device(train_step(before, before_opt, state.lr_scale, step))
                loss0 = float(outcome[2])
                if step == 0 and step_control is not None and step_control.first_step_tries > 1 and bool(outcome[4]):
                    scale, outcome, text = _first_step(train_step, state, step_control, loss0, outcome)
                    state = state.replace(lr_scale=state.lr_scale * scale)
                    state.events.append(text)
                trainable, opt_state, loss, gnorm, ok = _on_one_device(outcome)
                ok = bool(ok)
                loss, gnorm = float(loss), float(gnorm)
                record: dict[str, Any] = {
                    "step": step + 1,
                    "loss": loss if np.isfinite(loss) else None,
                    "grad_norm": gnorm if np.isfinite(gnorm) else None,
                    "accepted": ok,
                }
                event = None
                if not ok:
                    state = state.replace(n_rejected=state.n_rejected + 1, lr_scale=state.lr_scale * 0.5, step=step + 1)
                elif step_control is not None and step_control.gradient_jumped(gnorm, state.history, state.since):
                    record["accepted"] = False
                    state, event = diverged(
                        state.replace(step=step + 1),
                        f"the gradient norm jumped to {gnorm:.3g}, over {step_control.grad_jump:g}× its "
                        "recent median (the step was not applied)",
                    )
                else:
                    if state.anchor_loss is None or loss < state.anchor_loss:
                        # The parameters at which the lowest loss was seen, with the optimiser state they had then.
                        state = state.replace(anchor=before, anchor_opt=before_opt, anchor_loss=loss, anchor_step=step)
                    state = state.replace(trainable=trainable, opt_state=opt_state, step=step + 1)
                if per_step_rollouts is not None:
                    record["rollouts"] = per_step_rollouts * (step + 1)
                if schedule is not None:
                    record["horizon"] = stage.horizon
                    sharpness_now = getattr(stage.family, "sharpness", None)
                    record["sharpness"] = None if sharpness_now is None else float(sharpness_now)
                state.history.append(record)
                if step_control is not None and event is None and record["accepted"]:
                    median = step_control.window_median(state.history, state.since)
                    if step_control.loss_rose(median, state.best_median):
                        state, event = diverged(
                            state,
                            f"the loss rose to a median of {median:.4g} over the last "
                            f"{step_control.window} steps, over {1 + step_control.rise:g}× its best "
                            f"{state.best_median:.4g}",
                        )
                    elif median is not None and (state.best_median is None or median < state.best_median):
                        state = state.replace(best_median=median)
                if (step + 1) % eval_every == 0 or step + 1 == steps:
                    last_test = evaluator.test(state.trainable, stage.family)
                    last_test_step = step + 1
                    record["test"] = last_test
                    if validate:
                        val = evaluator.validation(state.trainable)
                        record["validation"] = val
                        score = _score(val)
                        if state.best_score is None or score < state.best_score:
                            state = state.replace(
                                best=state.trainable, best_opt=state.opt_state, best_step=step + 1, best_score=score
                            )
                        elif (
                            step_control is not None
                            and event is None
                            and final_stage(step)
                            and step_control.validation_fell(score, state.best_score)
                        ):
                            state, event = diverged(
                                state,
                                f"the hard validation fell to success {100 * val['success_rate']:.0f} % "
                                f"and objective {_fmt(val['objective_hard'])} (best: step "
                                f"{state.best_step}, {100 * -state.best_score[0]:.0f} % and "
                                f"{state.best_score[1]:.4g})",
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
                    scale=f"{state.lr_scale:.3g}",
                    diverged=state.n_diverged,
                    rejected=state.n_rejected,
                )
                stop = False
                if callback is not None:
                    info = StepInfo(
                        step + 1,
                        combine(state.trainable, static),
                        record["loss"],
                        record["grad_norm"],
                        record["accepted"],
                        record,
                    )
                    stop = bool(callback(info))
                    if several:
                        stop = distributed.any_process(stop)  # all processes stop together, or the others would hang
                if step_control is not None and state.n_diverged > step_control.max_divergences and state.step < steps:
                    state.events.append(
                        f"step {state.step}: stopped after {state.n_diverged} divergences "
                        f"(step scale ×{state.lr_scale:.3g}): smaller steps do not help here; "
                        "look at pendjax.tune.diagnose"
                    )
                    state = state.replace(stopped_early=True)
                    stop = True
                checkpointer.save(state, last=step + 1 == steps or stop)
                if stop:
                    break
        finally:
            bar.close()
        final, final_step, test, improved = evaluator.select(state, trainable0, keep, last_test, last_test_step)
        params = combine(final, static)
        physical = problem.family.physical(params) if callable(getattr(problem.family, "physical", None)) else {}
        return TuneResult(
            params=params,
            physical=physical,
            history=state.history,
            test=test,
            n_rejected=state.n_rejected,
            problem=problem,
            config=config,
            best_step=final_step if keep == "best" else None,
            improved=improved,
            n_diverged=state.n_diverged,
            events=list(state.events),
            step_scale=state.lr_scale,
            stopped_early=bool(state.stopped_early),
        )
