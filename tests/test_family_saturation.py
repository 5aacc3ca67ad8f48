"""Every tuning family's smooth actuator limit is a choice (``saturation_kind``).

Tried on a plant pendjax does not ship.
"""

import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import pendjax as pj
from pendjax.plants import cartpole_000, reaction_wheel_004
from pendjax.tune import Box, Problem, tune
from pendjax.tune.families import SMOOTH_SATURATIONS, EnergyFamily, LQRFamily, PolePlacementFamily, SlidingModeFamily
from pendjax.tune.hybrid import SwingUpFamily, WheelSwingUpFamily

sys.path.insert(0, str(Path(__file__).parent))
import user_rig  # noqa: E402

U_MAX = 0.4


def _families(kind):
    cart = cartpole_000()
    motor = user_rig.MotorPendulum()
    return [
        (LQRFamily(motor, U_MAX, saturation_kind=kind), {}),
        (PolePlacementFamily(motor, U_MAX, saturation_kind=kind), {"poles": [-4.0, -5.0]}),
        (SlidingModeFamily(cart, 5.0, saturation_kind=kind), {}),
        (EnergyFamily(cart, u_max=5.0, saturation_kind=kind), {}),
        (SwingUpFamily(cart, 5.0, saturation_kind=kind), {}),
        (WheelSwingUpFamily(reaction_wheel_004(), 0.5, saturation_kind=kind), {}),
    ]


def _limits(controller):
    """Every Saturation inside a built controller (its own, its stabiliser's, a sampled law's)."""
    leaves = jax.tree.leaves(controller, is_leaf=lambda x: isinstance(x, pj.Saturation))
    return [leaf for leaf in leaves if isinstance(leaf, pj.Saturation)]


@pytest.mark.parametrize("kind", SMOOTH_SATURATIONS)
def test_every_family_builds_its_smooth_limit_of_the_chosen_kind_and_the_hard_clip_for_truth(kind):
    for family, init in _families(kind):
        params = family.init(**init)
        smooth, hard = _limits(family.build(params, True)), _limits(family.build(params, False))
        assert smooth and {s.kind for s in smooth} == {kind}, type(family).__name__
        assert hard and {s.kind for s in hard} == {"hard"}, type(family).__name__


@pytest.mark.parametrize(
    "make",
    [
        lambda: LQRFamily(user_rig.MotorPendulum(), U_MAX, saturation_kind="hard"),
        lambda: SwingUpFamily(cartpole_000(), 5.0, saturation_kind="Polynomial"),
        lambda: WheelSwingUpFamily(reaction_wheel_004(), 0.5, saturation_kind=None),
    ],
)
def test_a_saturation_kind_that_is_not_smooth_is_refused_by_name(make):
    with pytest.raises(ValueError, match=r"saturation_kind must be one of .*softplus.*polynomial"):
        make()


def _problem(kind, **kw):
    plant = user_rig.MotorPendulum()
    family = LQRFamily(plant, U_MAX, saturation_kind=kind)
    settings = dict(
        plant=plant,
        family=family,
        initial_states=Box((-0.6, -1.0), (0.6, 1.0)),
        start=family.init(),
        horizon=1.5,
        batch=32,
        test_batch=64,
        input_limit=U_MAX,
    )
    settings.update(kw)
    return Problem(**settings)


def test_the_polynomial_limit_gives_the_smooth_loss_gradient_of_central_differences_on_a_users_plant():
    problem = _problem("polynomial")
    params = problem.start
    x0, plants = problem.train_batch(0)
    loss = jax.jit(lambda p: problem.loss(p, x0, plants))
    grad = jax.grad(loss)(params)
    # The start saturates from the box's corners (|K x| > u_max there), so the corner pieces are exercised.
    u = -(problem.family.build(params, False).K @ x0.T)
    assert float(jnp.max(jnp.abs(u))) > U_MAX
    h = 1e-5
    for name in ("log_q", "log_r"):
        for i in range(params[name].shape[0]):
            e = jnp.zeros_like(params[name]).at[i].set(h)
            up = dict(params, **{name: params[name] + e})
            down = dict(params, **{name: params[name] - e})
            fd = (float(loss(up)) - float(loss(down))) / (2 * h)
            np.testing.assert_allclose(float(grad[name][i]), fd, rtol=1e-5, atol=1e-9)


def test_tuning_with_the_polynomial_limit_improves_the_hard_held_out_objective_on_a_users_plant():
    result = tune(_problem("polynomial"), steps=30, eval_every=15, progress=False)
    from pendjax.tune.report import compare

    rows = compare(result)
    tuned, start = rows["tuned"]["metrics"], rows["classical (start)"]["metrics"]
    # Judged under the hard clip, as every reported result is.
    assert tuned["objective_hard"] < 0.9 * start["objective_hard"]
    assert np.isfinite(tuned["objective_smooth"]) and tuned["success_rate"] >= start["success_rate"]


def test_the_study_comparison_replaces_only_the_default_kind_and_restores_it():
    from pendjax.studies.compare_saturation import default_kind, tuned_results

    motor = user_rig.MotorPendulum()
    default, chosen = LQRFamily(motor, U_MAX), LQRFamily(motor, U_MAX, saturation_kind="tanh")
    params = default.init()
    with default_kind("polynomial"):
        assert default.build(params, True).saturation.kind == "polynomial"
        assert chosen.build(params, True).saturation.kind == "tanh"
        assert default.build(params, False).saturation.kind == "hard"
        wheel = WheelSwingUpFamily(reaction_wheel_004(), 0.5)  # the hybrid families' limit too
        assert {s.kind for s in _limits(wheel.build(wheel.init(), True))} == {"polynomial"}
    assert default.build(params, True).saturation.kind == "softplus"
    summary = {
        "tuning": {"tuned": {"objective_hard": 1.0, "success_rate": 0.5}, "classical": {"objective_hard": 2.0}},
        "rows": [{"tuned for 0-30": {"objective_hard": 3.0, "success_rate": 1.0}}],
    }
    assert tuned_results(summary) == {"tuning / tuned": (1.0, 0.5), "rows / 0 / tuned for 0-30": (3.0, 1.0)}
