"""The held-out judge of a tuning run: the hard test set, the validation draw, and which candidate is returned.

Every figure a run reports is the hard loop (hard saturation, sign and
switches) on states the optimiser never trained on: the test set
(:meth:`~pendjax.tune.Problem.test_set`) for the history and the result,
and a separate validation draw for choosing among candidates, so that the
choice is not made on the set that reports it.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .._pytree import combine
from .checkpoint import TrainState
from .problem import Problem

__all__ = ["Evaluator", "score"]


def score(metrics: dict) -> list:
    """Validation score, lower is better: success first, then the hard objective (non-finite is worst)."""
    obj = metrics["objective_hard"]
    return [-metrics["success_rate"], obj if obj is not None and np.isfinite(obj) else float("inf")]


def _fmt(value: Any) -> str:
    return "—" if value is None else f"{value:.4g}"


class Evaluator:
    """Hard evaluation of a run's candidates on held-out states, and the choice of the one returned.

    Parameters
    ----------
    problem : Problem
    static : pytree structure
        The non-trainable part of the parameters (``partition(start, is_trainable)[1]``).
    validate : bool
        Draw a validation set (needed to keep the best candidate, or for the
        step control's validation test).
    validation_batch : int, optional
        Its size (default: ``problem.test_batch``).
    """

    def __init__(self, problem: Problem, static: Any, validate: bool, validation_batch: int | None = None) -> None:
        self.problem = problem
        self.static = static
        self.validate = validate
        self.x_test, self.plants_test = problem.test_set()
        self.x_val: Any = None
        self.plants_val: Any = None
        if validate:
            self.x_val, self.plants_val = problem.validation_set(validation_batch)
        if validate and not np.all(np.isfinite(np.asarray(self.x_val))):
            raise ValueError(
                "initial_states: the validation draw (Problem.validation_set) holds non-finite states; "
                "the sampler must return finite initial states (or run with keep='last' and "
                "step_control=None, which validate nothing)"
            )

    def test(self, trainable: Any, family: Any = None) -> dict:
        """Hard metrics of ``trainable`` on the test set (``family``: a schedule stage's, for its smooth–hard gap)."""
        return self.problem.evaluate_params(combine(trainable, self.static), self.x_test, self.plants_test, family)

    def validation(self, trainable: Any) -> dict:
        """Hard score of ``trainable`` on the validation draw."""
        return self.problem.score_params(combine(trainable, self.static), self.x_val, self.plants_val)

    def select(
        self, state: TrainState, start: Any, keep: str, last_test: dict | None, last_test_step: int | None
    ) -> tuple[Any, int, dict, bool | None]:
        """``(trainable, step, test metrics, improved)`` of the candidate the run returns.

        ``keep="best"``: the best on the validation draw, unless it is worse
        than ``start`` on the test set (then the start, and an event says
        so); ``"last"``: the last parameters. ``last_test`` is reused when it
        was taken at the returned step.
        """
        final, final_step, test, improved = state.trainable, state.step, None, None
        if keep == "best" and state.best is not None:
            final, final_step = state.best, int(state.best_step or 0)
            improved = final_step != 0
            if not improved:
                state.events.append("no step beat the start on the hard validation draw: the start is returned")
            else:
                test = last_test if last_test_step == final_step and last_test is not None else self.test(final)
                start_test = self.test(start)
                if score(test) > score(start_test):
                    state.events.append(
                        f"step {final_step}, the best on the validation draw, is worse than the start on the held-out "
                        f"test set (success {100 * test['success_rate']:.0f} % vs {100 * start_test['success_rate']:.0f} %, "
                        f"objective {_fmt(test['objective_hard'])} vs {_fmt(start_test['objective_hard'])}): the start "
                        "is returned"
                    )
                    final, final_step, test, improved = start, 0, start_test, False
        if test is None:
            fresh = last_test is not None and last_test_step == state.step and final_step == state.step
            test = last_test if fresh and last_test is not None else self.test(final)
        return final, int(final_step), test, improved
