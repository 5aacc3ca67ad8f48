"""Step control for the tuning loop: a first-step search and divergence detection, with no knob to tune.

The optimiser's step size is a guess made for pendjax's presets; a user's
plant may need a step ten times smaller. :class:`StepControl` makes the
defaults safe without asking the user to tune the tuner:

* **First step.** Before the run, the optimiser's first update is tried at
  its own step size and at successive halvings; the largest that lowers the
  loss of the first training draw is kept as the run's step scale.
* **Divergence.** The run is watched for a loss that rises well above its
  best (the median over a window of steps against the best such median), a
  jump in the gradient norm, and the hard validation falling. Each is
  answered the same way: back to the best parameters seen (with their
  optimiser state), smaller steps from then on, and an event stated in words
  in the history and the result.

Everything here is plain Python over scalars the loop already has; no
program is compiled for it.
"""

from __future__ import annotations

import dataclasses
import math
import numbers

import numpy as np

__all__ = ["StepControl"]


def _positive(value, name, integer=False):
    kind = numbers.Integral if integer else numbers.Real
    if isinstance(value, bool) or not isinstance(value, kind) or not math.isfinite(value) or not value > 0:
        raise ValueError(f"StepControl.{name} must be a positive {'integer' if integer else 'number'}, got {value!r}")
    return int(value) if integer else float(value)


@dataclasses.dataclass(frozen=True)
class StepControl:
    """How :func:`~pendjax.tune.tune` chooses its step scale and answers divergence.

    Parameters
    ----------
    window : int
        Steps per window: the loss's median over the last ``window`` accepted
        steps is compared with the best such median so far.
    rise : float
        Divergence when that median exceeds ``(1 + rise)`` times the best one
        (1.0: the loss doubled); the batch is drawn afresh every step, so a
        single step's loss is too noisy to judge by.
    grad_jump : float
        Divergence when a step's gradient norm exceeds ``grad_jump`` times the
        median norm of the last ``window`` steps (a cliff, or a batch that
        fell). The step is not applied.
    validation_drop : float
        Divergence when a held-out validation's success rate falls this far
        below the best validation's (an absolute difference of rates: 0.1 is
        ten points), or its hard objective rises above ``(1 + rise)`` times
        the best at no better success rate. With a :class:`Schedule`, only in
        its last stage (a curriculum's earlier stages are expected to look
        worse on the full-horizon hard validation).
    shrink : float
        Factor on the step scale after each divergence, in (0, 1). The
        optimiser state comes back as it was at the parameters returned to,
        its schedule's position included: after a late return to an early
        step a decaying schedule steps larger again, times the shrunk scale.
    first_step_tries : int
        Step scales tried on the first step: 1, ``shrink``, ``shrink²``, ...
        (1 turns the search off). The first that lowers the first draw's loss
        is kept; if none does, the smallest.
    max_divergences : int
        The run stops (and says so) at the first divergence beyond this many:
        the step scale is then ``shrink ** (max_divergences + 1)`` of the
        optimiser's, and descent is not what is failing. A resumed run that
        had stopped stays stopped.
    """

    window: int = 10
    rise: float = 1.0
    grad_jump: float = 1e3
    validation_drop: float = 0.1
    shrink: float = 0.5
    first_step_tries: int = 6
    max_divergences: int = 6

    def __post_init__(self):
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731 (frozen dataclass normalisation)
        for name in ("window", "first_step_tries", "max_divergences"):
            set_(name, _positive(getattr(self, name), name, integer=True))
        for name in ("rise", "grad_jump", "validation_drop"):
            set_(name, _positive(getattr(self, name), name))
        shrink = _positive(self.shrink, "shrink")
        if not shrink < 1:
            raise ValueError(f"StepControl.shrink must be in (0, 1), got {self.shrink!r}")
        set_("shrink", shrink)

    # ------------------------------------------------------------ tests on the loop's scalars

    def first_scales(self) -> list[float]:
        """The step scales the first step tries, largest first."""
        return [self.shrink**i for i in range(self.first_step_tries)]

    def window_median(self, history: list, since: int) -> float | None:
        """Median loss of the last ``window`` accepted steps after step ``since``; ``None`` until there are as many."""
        losses = [h["loss"] for h in history if h["step"] > since and h["accepted"] and h["loss"] is not None]
        if len(losses) < self.window:
            return None
        return float(np.median(losses[-self.window :]))

    def loss_rose(self, median: float | None, best_median: float | None) -> bool:
        """The window's median is more than ``1 + rise`` times the best (both finite; negative losses compared by
        their excess over the best)."""
        if median is None or best_median is None:
            return False
        return median - best_median > self.rise * max(abs(best_median), 1e-300)

    def gradient_jumped(self, grad_norm: float, history: list, since: int) -> bool:
        """``grad_norm`` exceeds ``grad_jump`` times the median of the last ``window`` accepted steps' norms."""
        norms = [h["grad_norm"] for h in history if h["step"] > since and h["accepted"] and h["grad_norm"] is not None]
        if len(norms) < self.window or not math.isfinite(grad_norm):
            return False
        return grad_norm > self.grad_jump * max(float(np.median(norms[-self.window :])), 1e-300)

    def validation_fell(self, score: list, best: list | None) -> bool:
        """``score`` (``[-success, objective]``) is far worse than ``best``: success fell by ``validation_drop``,
        or the objective rose by ``rise`` at no better success."""
        if best is None:
            return False
        success, best_success = -score[0], -best[0]
        if success < best_success - self.validation_drop:
            return True
        obj, best_obj = score[1], best[1]
        if success <= best_success and math.isfinite(best_obj):
            return not math.isfinite(obj) or obj - best_obj > self.rise * max(abs(best_obj), 1e-300)
        return False
