"""Every tuning family's smooth actuator limit is a choice (``limit``, a Saturation object).

Tried on a plant pendjax does not ship.
"""

import dataclasses
import functools
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import pendjax as pj
from pendjax.actuators import SATURATIONS, Clip, Hard, PolynomialClip, Saturation, Smooth, SoftplusClip, TanhClip
from pendjax.plants import cartpole_000, reaction_wheel_004
from pendjax.tune import Box, Candidate, Problem, tune, with_sharpness
from pendjax.tune.families import EnergyFamily, LQRFamily, PolePlacementFamily, SlidingModeFamily, as_family
from pendjax.tune.swing_up import SwingUpFamily, WheelSwingUpFamily

sys.path.insert(0, str(Path(__file__).parent))
import user_rig  # noqa: E402

U_MAX = 0.4

#: The smooth limits a family may descend on (every form but the hard clip).
SMOOTH_KINDS = tuple(k for k in SATURATIONS if k != "hard")


def _families(kind):
    cart = cartpole_000()
    motor = user_rig.MotorPendulum()
    cls = SATURATIONS[kind]
    return [
        (LQRFamily(motor, cls(U_MAX)), {}),
        (PolePlacementFamily(motor, cls(U_MAX)), {"poles": [-4.0, -5.0]}),
        (SlidingModeFamily(cart, cls(5.0)), {}),
        (EnergyFamily(cart, limit=cls(5.0)), {}),
        (SwingUpFamily(cart, cls(5.0)), {}),
        (WheelSwingUpFamily(reaction_wheel_004(), cls(0.5)), {}),
    ]


def _limits(controller):
    """Every Saturation inside a built controller (its own, its stabiliser's, a sampled law's)."""
    leaves = jax.tree.leaves(controller, is_leaf=lambda x: isinstance(x, pj.Saturation))
    return [leaf for leaf in leaves if isinstance(leaf, pj.Saturation)]


@pytest.mark.parametrize("kind", SMOOTH_KINDS)
def test_every_family_builds_its_smooth_limit_of_the_chosen_kind_and_the_hard_clip_for_truth(kind):
    for family, init in _families(kind):
        params = family.init(**init)
        smooth, hard = _limits(family.build(params, True)), _limits(family.build(params, False))
        assert smooth and {type(s) for s in smooth} == {SATURATIONS[kind]}, type(family).__name__
        assert hard and {type(s) for s in hard} == {Clip}, type(family).__name__


@pytest.mark.parametrize(
    "make",
    [
        lambda: LQRFamily(user_rig.MotorPendulum(), "hard"),
        lambda: SwingUpFamily(cartpole_000(), "Polynomial"),
        lambda: WheelSwingUpFamily(reaction_wheel_004(), 0.5),
    ],
)
def test_a_limit_that_is_not_a_saturation_object_is_refused_by_name(make):
    with pytest.raises(ValueError, match=r"limit must be an actuator limit .*SoftplusClip.*or None"):
        make()


def test_a_hybrid_family_needs_a_limit_and_smooth_smoothing():
    with pytest.raises(ValueError, match=r"SwingUpFamily needs an actuator limit"):
        SwingUpFamily(cartpole_000(), None)
    with pytest.raises(
        ValueError, match=r"EnergyFamily\.smoothing must be a smooth surrogate .*pendjax\.actuators\.Smooth"
    ):
        EnergyFamily(cartpole_000(), smoothing=Hard())
    with pytest.raises(ValueError, match=r"WheelSwingUpFamily\.smoothing must be"):
        WheelSwingUpFamily(reaction_wheel_004(), SoftplusClip(0.5), smoothing=20.0)


def _problem(kind, **kw):
    plant = user_rig.MotorPendulum()
    family = LQRFamily(plant, SATURATIONS[kind](U_MAX))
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


def test_the_study_comparison_runs_each_study_with_its_kind_and_a_chosen_limit_is_kept():
    """The comparison hands each study ``--saturation KIND``; a study builds its families' limits from the kind,
    so the default family descends on that kind, a family given its own form keeps it, and truth is the hard clip.
    (Before: a context manager that replaced the families' default kind.)"""
    from pendjax.studies.common import SMOOTH_LIMITS, smooth_limit
    from pendjax.studies.compare_saturation import study_args, tuned_results

    assert SMOOTH_LIMITS == SMOOTH_KINDS and smooth_limit() is SoftplusClip
    args = study_args("polynomial", Path("out"), True)
    assert args[args.index("--saturation") + 1] == "polynomial" and "--quick" in args
    with pytest.raises(ValueError, match="smooth limit must be one of"):
        smooth_limit("hard")
    motor = user_rig.MotorPendulum()
    default, chosen = LQRFamily(motor, smooth_limit("polynomial")(U_MAX)), LQRFamily(motor, TanhClip(U_MAX))
    params = default.init()
    assert type(default.build(params, True).saturation) is PolynomialClip
    assert type(chosen.build(params, True).saturation) is TanhClip
    assert type(default.build(params, False).saturation) is Clip
    wheel = WheelSwingUpFamily(reaction_wheel_004(), smooth_limit("polynomial")(0.5))  # the hybrid families' too
    assert {type(s) for s in _limits(wheel.build(wheel.init(), True))} == {PolynomialClip}
    assert type(LQRFamily(motor, smooth_limit()(U_MAX)).build(params, True).saturation) is SoftplusClip
    summary = {
        "tuning": {"tuned": {"objective_hard": 1.0, "success_rate": 0.5}, "classical": {"objective_hard": 2.0}},
        "rows": [{"tuned for 0-30": {"objective_hard": 3.0, "success_rate": 1.0}}],
    }
    assert tuned_results(summary) == {"tuning / tuned": (1.0, 0.5), "rows / 0 / tuned for 0-30": (3.0, 1.0)}


# ------------------------------------------------------------------ options as objects: families and configs


@functools.partial(jax.tree_util.register_dataclass, data_fields=["K", "limit", "smoothing"], meta_fields=[])
@dataclasses.dataclass(frozen=True)
class KickedFeedback:
    """A user's law, not pendjax's: ``u = limit(-K x + 0.05 sign(θ̇))``, its limit and sign pendjax's option objects."""

    K: jax.Array
    limit: Saturation = SoftplusClip(U_MAX)
    smoothing: Hard | Smooth = Smooth(20.0)

    def output(self, t, x, z):
        u = -(self.K @ x) + 0.05 * self.smoothing.sign(x[1])
        return self.limit(jnp.reshape(u, (1,)))


def _kicked(params):
    return KickedFeedback(K=params["K"])


def test_a_users_own_controller_from_a_one_argument_function_is_hardened_for_the_hard_evaluation():
    params = {"K": jnp.array([2.0, 0.3])}
    design = Candidate.from_family(_kicked, params)
    assert design.smooth.limit == SoftplusClip(U_MAX) and design.smooth.smoothing == Smooth(20.0)
    assert design.hard.limit == Clip(U_MAX) and design.hard.smoothing == Hard()
    np.testing.assert_array_equal(design.hard.K, params["K"])
    family = as_family(_kicked)
    assert family.build(params, False) == KickedFeedback(K=params["K"], limit=Clip(U_MAX), smoothing=Hard())
    assert family.build(params, True).limit == SoftplusClip(U_MAX)
    # Problem.evaluate_params judges the hardened law: its hard objective is the hard controller's, not the smooth one's.
    plant = user_rig.MotorPendulum()
    problem = Problem(
        plant=plant,
        family=_kicked,
        initial_states=Box((-0.6, -1.0), (0.6, 1.0)),
        start=params,
        horizon=0.5,
        batch=8,
        test_batch=16,
        input_limit=U_MAX,
    )
    metrics = problem.evaluate_params(params)
    hard = KickedFeedback(K=params["K"], limit=Clip(U_MAX), smoothing=Hard())
    assert metrics["objective_hard"] == pytest.approx(problem.score(hard)["objective_hard"], rel=1e-12)
    smooth_score = problem.score(_kicked(params))["objective_hard"]
    assert smooth_score != pytest.approx(metrics["objective_hard"], rel=1e-9)


def test_two_families_differing_only_in_their_limits_values_share_one_compiled_program():
    problem = _problem("softplus", horizon=0.3, batch=8, test_batch=16)
    params = problem.start
    problem.evaluate_params(params)
    tune(problem, steps=2, eval_every=2, progress=False)
    family = LQRFamily(user_rig.MotorPendulum(), SoftplusClip(0.5, 35.0))
    other = dataclasses.replace(problem, family=family)
    with pj.count_compiles() as log:
        sharper = problem.evaluate_params(params, family=family)
        result = tune(other, steps=2, eval_every=2, progress=False)
    assert log.n == 0, log.names
    assert sharper["objective_smooth"] != problem.evaluate_params(params)["objective_smooth"]
    assert np.isfinite(result.test["objective_hard"])
    with pj.count_compiles() as log:  # another form of limit is another structure: a program of its own
        problem.evaluate_params(params, family=LQRFamily(user_rig.MotorPendulum(), PolynomialClip(U_MAX)))
    assert log.n >= 1


def test_with_sharpness_of_a_family_changes_its_limit_and_smoothing_not_its_hard_stabiliser():
    family = EnergyFamily(cartpole_000())
    assert family.limit == SoftplusClip(1.0, 20.0) and family.smoothing == Smooth(20.0) and family.sharpness == 20.0
    sharp = with_sharpness(family, 40.0)
    assert sharp.limit == SoftplusClip(1.0, 40.0) and sharp.smoothing == Smooth(40.0) and sharp.sharpness == 40.0
    assert sharp.stabilizer.saturation == Clip(1.0) == family.stabilizer.saturation
    built = sharp.build(sharp.init(), True)
    assert built.smoothing == Smooth(100.0) and built.pump.smoothing == Smooth(40.0)  # the supervisor at 2.5 times
    assert LQRFamily(user_rig.MotorPendulum()).sharpness is None  # no limit: nothing smooth


def test_tune_config_saturation_key_round_trips_and_builds_the_limit():
    from pendjax.tune import ConfigError, TuneConfig

    cfg = TuneConfig.from_dict({"saturation": "polynomial", "sharpness": 10.0, "u_max": 0.5})
    assert TuneConfig().saturation == "softplus"
    assert cfg.to_dict()["saturation"] == "polynomial"
    assert TuneConfig.from_dict(cfg.to_dict()) == cfg
    plant = cfg.make_plant()
    assert cfg.make_family(plant, "lqr", {}).limit == PolynomialClip(0.5, 10.0)
    energy = cfg.make_family(pj.preset("003"), "energy", {})
    assert energy.limit == PolynomialClip(0.5, 10.0) and energy.smoothing == Smooth(10.0)
    hard = TuneConfig.from_dict({"saturation": "hard"})
    assert hard.make_family(hard.make_plant(), "lqr", {}).limit == Clip(0.45)
    assert TuneConfig().make_family(plant, "lqr", {}).limit == SoftplusClip(0.45, 20.0)
    with pytest.raises(ConfigError, match=r"saturation: must be one of \('hard', 'tanh', 'softplus'"):
        TuneConfig.from_dict({"saturation": "bogus"})
    with pytest.raises(ConfigError, match=r"family_args: saturation_kind is now the config's own key: saturation = "):
        TuneConfig.from_dict({"family_args": {"saturation_kind": "polynomial"}})


def test_tune_config_saturation_key_from_a_toml_file(tmp_path):
    from pendjax.tune import load_config

    path = tmp_path / "tune.toml"
    path.write_text('plant = "000"\nfamily = "lqr"\nsaturation = "tanh"\nsharpness = 5.0\n')
    cfg = load_config(path)
    assert cfg.saturation == "tanh"
    problem = cfg.problem()
    assert problem.family.limit == TanhClip(0.45, 5.0)
    assert type(problem.family.build(problem.start, False).saturation) is Clip
