"""Zeroth-order search over designs: the ranking equals separate evaluations of each candidate."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pendjax.cli import DEFAULT_TUNE
from pendjax.tune import TuneConfig, perturb, search


def _problem():
    return TuneConfig.from_dict(dict(DEFAULT_TUNE, batch=8, horizon=1.0, x0_low=[0, -0.6, 0, 0],
                                     x0_high=[0, 0.6, 0, 0])).problem()


def test_perturb_keeps_the_start_first_and_stays_in_the_box():
    p = {"log_q": jnp.zeros(4), "log_r": jnp.zeros(1)}
    c = perturb(p, 16, scale={"log_q": 0.5, "log_r": 0.0}, key=jax.random.PRNGKey(1))
    assert c["log_q"].shape == (16, 4) and c["log_r"].shape == (16, 1)
    np.testing.assert_array_equal(np.asarray(c["log_q"][0]), 0.0)
    assert float(jnp.max(jnp.abs(c["log_q"]))) <= 0.5 and float(jnp.max(jnp.abs(c["log_r"]))) == 0.0
    assert float(jnp.std(c["log_q"][1:])) > 0.1
    with pytest.raises(ValueError, match="n must be"):
        perturb(p, 0)


def test_search_ranks_candidates_as_separate_evaluations_do():
    problem = _problem()
    start = problem.start
    # Candidates: the start, much heavier input weights (too weak to hold 0.6 rad) and lighter ones.
    cands = jax.tree.map(lambda a: jnp.stack([a, a, a]), start)
    cands["log_r"] = cands["log_r"].at[1].set(8.0).at[2].set(-4.0)
    found = search(problem, cands, n_states=8, key=jax.random.PRNGKey(5))
    x0 = problem.sample_x0(jax.random.PRNGKey(5), 8)
    fam = problem.family
    expected = []
    for i in range(3):
        p = jax.tree.map(lambda a: a[i], cands)
        m = problem.evaluate(fam.build(p, False), None, x0)
        expected.append((-m["success_rate"], m["objective_hard"]))
        assert found.success[i] == pytest.approx(m["success_rate"])
        # The search batches the controller (vmap layout), evaluate the states (component layout): the same
        # arithmetic in another order, which the hard clip's kinks amplify from rounding to ~1e-8.
        assert found.objective[i] == pytest.approx(m["objective_hard"], rel=1e-6)
    assert found.rollouts == 24
    assert found.order[0] == min(range(3), key=lambda i: expected[i])
    np.testing.assert_array_equal(np.asarray(found.best["log_r"]), np.asarray(cands["log_r"][found.order[0]]))
    assert sorted(found.order.tolist()) == [0, 1, 2]
