"""Programs are keyed on structure: work that differs only in values compiles nothing new.

Counted with JAX's own compilation events (pendjax.count_compiles).
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

import pendjax as pj
from pendjax.tune import DEFAULT_TUNE, Box, TuneConfig, default_optimizer, tune

pytestmark = pytest.mark.xdist_group("compiles")

SMALL = dict(DEFAULT_TUNE, batch=8, test_batch=16, horizon=0.3)


@pytest.fixture(scope="module")
def problem():
    return TuneConfig.from_dict(SMALL).problem()


def _other_values(problem):
    """The same structure with every value changed: bounds, seeds, the actuator limit, the start, the plant."""
    return dataclasses.replace(
        problem,
        seed=11,
        test_seed=12,
        initial_states=Box([0.0, -0.4, 0.0, 0.0], [0.0, 0.2, 0.0, 0.0]),
        plant=problem.plant.replace(m=problem.plant.m * 1.1),
        family=dataclasses.replace(problem.family, limit=dataclasses.replace(problem.family.limit, u_max=0.6)),
        start={k: v + 0.1 for k, v in problem.start.items()},
    )


def test_count_compiles_sees_a_new_program():
    f = jax.jit(lambda x: jnp.sin(x) * 3.0 + 1.0)
    a, b, c = np.arange(7.0), np.arange(7.0) + 1, np.arange(9.0)
    with pj.count_compiles() as log:
        f(a)
        f(b)
    assert log.n == 1 and log.seconds > 0 and "<lambda>" in log.names[0]
    with pj.count_compiles() as log:
        f(c)  # a new shape is a new program
    assert log.n == 1


def test_second_tune_with_other_values_compiles_nothing(problem):
    tune(problem, steps=3, eval_every=3, progress=False)
    other = _other_values(problem)  # (making it runs a few eager operations: before the count)
    with pj.count_compiles() as log:
        result = tune(other, steps=5, eval_every=5, progress=False)  # other step count: the default optimiser's too
    assert log.n == 0, log.names
    assert np.isfinite(result.test["objective_hard"])


def test_a_users_optimizer_object_is_compiled_once(problem):
    opt = optax.sgd(1e-3)
    tune(problem, opt, steps=2, eval_every=2, progress=False)
    other = _other_values(problem)
    with pj.count_compiles() as log:
        tune(other, opt, steps=2, eval_every=2, progress=False)
    assert log.n == 0, log.names


def test_evaluation_and_score_compile_once_per_structure(problem):
    ctrl = problem.family.build(problem.start, False)
    problem.evaluate(ctrl)
    problem.score(ctrl)
    other = _other_values(problem)
    ctrl2 = other.family.build(other.start, False)
    with pj.count_compiles() as log:
        m = other.evaluate(ctrl2)
        s = other.score(ctrl2)
    assert log.n == 0, log.names
    assert m["success_rate"] == s["success_rate"]


def test_a_new_structure_is_a_new_program(problem):
    tune(problem, steps=2, eval_every=2, progress=False)
    longer = dataclasses.replace(problem, horizon=0.4)  # more steps: a different program
    with pj.count_compiles() as log:
        tune(longer, steps=2, eval_every=2, progress=False)
    assert any("_train_step" in name for name in log.names), log.names


def test_default_optimizer_keeps_optax_cosine_adam():
    """The default's hyperparameters moved into its state; its updates are optax's cosine-decayed Adam, bitwise."""
    params = {"a": jnp.array([1.0, -2.0, 0.5])}
    ref = optax.chain(optax.clip_by_global_norm(0.7), optax.adam(optax.cosine_decay_schedule(0.3, 12, alpha=0.05)))
    ours = default_optimizer(12, lr=0.3, clip_norm=0.7)
    s_ref, s_ours, p_ref, p_ours = ref.init(params), ours.init(params), params, params
    for i in range(20):  # past the end of the decay too
        g = {"a": jnp.array([np.sin(i), 2 * np.cos(i), -1.0])}
        u_ref, s_ref = ref.update(g, s_ref, p_ref)
        u_ours, s_ours = ours.update(g, s_ours, p_ours)
        p_ref, p_ours = optax.apply_updates(p_ref, u_ref), optax.apply_updates(p_ours, u_ours)
    np.testing.assert_array_equal(p_ref["a"], p_ours["a"])
    with pytest.raises(ValueError, match="lr"):
        default_optimizer(10, lr=0.0)
