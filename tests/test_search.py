"""Zeroth-order search over designs: the ranking equals separate evaluations of each candidate."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pendjax.tune import DEFAULT_TUNE, TuneConfig, perturb, search


def _problem():
    return TuneConfig.from_dict(
        dict(DEFAULT_TUNE, batch=8, horizon=1.0, x0_low=[0, -0.6, 0, 0], x0_high=[0, 0.6, 0, 0])
    ).problem()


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


def test_search_takes_a_users_plant_and_a_policy_family_with_a_function_leaf():
    """A plant pendjax does not ship (a torque-driven rod) and a family that returns a Policy (its fn is a
    static leaf that vmap cannot carry): the search judges every candidate as a separate evaluation does."""
    import dataclasses

    import pendjax as pj
    from pendjax.tune import Box, Problem

    @jax.tree_util.register_dataclass
    @dataclasses.dataclass(frozen=True)
    class TorqueRod:
        g: float = 9.81
        l: float = 0.5
        state_dim = 2
        input_dim = 1
        angle_indices = (0,)

        def dynamics(self, x, u, d=0.0):
            return jnp.stack([x[1], self.g / self.l * jnp.sin(x[0]) + u[0] + d])

    def pd(params, x):
        return 2.0 * jnp.tanh(-(params["k"][0] * x[0:1] + params["k"][1] * x[1:2]) / 2.0)

    problem = Problem(
        plant=TorqueRod(),
        family=lambda p: pj.controllers.Policy(pd, p),
        start={"k": jnp.array([30.0, 5.0])},
        initial_states=Box(low=(-0.5, -0.5), high=(0.5, 0.5)),
        horizon=1.0,
        dt=5e-3,
        batch=4,
        test_batch=4,
    )
    cands = {"k": jnp.array([[30.0, 5.0], [0.5, 0.1]])}  # the second is too weak to hold the rod
    found = search(problem, cands, n_states=6, key=jax.random.PRNGKey(2))
    x0 = problem.sample_x0(jax.random.PRNGKey(2), 6)
    for i in range(2):
        m = problem.evaluate(problem.family.build({"k": cands["k"][i]}, False), None, x0)
        assert found.success[i] == pytest.approx(m["success_rate"])
        assert found.objective[i] == pytest.approx(m["objective_hard"], rel=1e-6)
    assert found.objective[0] < found.objective[1]
