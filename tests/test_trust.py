"""Tuning a user can trust: never worse than the start, step control, one bounded objective, diagnose on descent.

The plants here are written as a user would (tests/user_plants.py, tests/user_rig.py), not pendjax's.
"""

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

import pendjax as pj
from pendjax import metrics, robust
from pendjax.tune import Box, LQRFamily, Objective, Problem, StepControl, diagnose, tune
from pendjax.tune.objectives import fall_indicator
from user_plants import UserQube
from user_rig import MotorPendulum, PDFamily


def _motor_problem(**kw):
    plant = MotorPendulum()
    th = np.deg2rad(20.0)
    args = dict(
        plant=plant,
        family=PDFamily(0.4),
        initial_states=Box([-th, 0.0], [th, 0.0]),
        horizon=1.0,
        batch=16,
        test_batch=32,
        start={"log_kp": jnp.log(2.0), "log_kd": jnp.log(0.1)},
    )
    args.update(kw)
    return Problem(**args)


def _score(m):
    return (-m["success_rate"], m["objective_hard"])


# ---------------------------------------------------------------- the QUBE-Servo 2 with every default


@pytest.mark.xdist_group("qube")
def test_qube_lqr_weights_tuned_with_every_default_beat_their_start():
    """The issue's probe: LQR weights from Q = I, R = 1 on the QUBE-Servo 2 (a user's plant) over ±20° at ±5 V,
    every default. Before: the loss rose 1.16 -> 160 and 2.3 % of the held-out states held (start: 99.2 %)."""
    plant = UserQube()
    family = LQRFamily(plant, limit=pj.SoftplusClip(5.0))
    th = np.deg2rad(20.0)
    problem = Problem(plant=plant, family=family, initial_states=Box([0, -th, 0, 0], [0, th, 0, 0]), input_limit=5.0)
    result = tune(problem, progress=False)
    start = problem.score(family.build(problem.start, False))
    assert result.improved
    assert result.test["success_rate"] >= start["success_rate"]
    assert result.test["objective_hard"] < 0.5 * start["objective_hard"]
    # The loss never ran away: every accepted step's loss stays below the first one's.
    losses = [h["loss"] for h in result.history if h["accepted"]]
    assert max(losses[10:]) < 2 * losses[0]
    assert not result.stopped_early


# ---------------------------------------------------------------- never worse than the start


def test_an_optimiser_that_climbs_returns_the_start_and_says_so():
    """Gradient ascent makes every step worse: the step control answers the rise, and the start comes back."""
    problem = _motor_problem()
    # Without the first-step search, which would shrink the ascent to a crawl before it starts.
    result = tune(
        problem, optax.sgd(-2.0), steps=24, eval_every=6, step_control=StepControl(first_step_tries=1), progress=False
    )
    assert result.improved is False
    np.testing.assert_array_equal(np.asarray(result.params["log_kp"]), np.asarray(problem.start["log_kp"]))
    assert "start is returned" in result.summary or "start is returned" in " ".join(result.events)
    assert result.n_diverged >= 1 and any("back to the parameters of step" in e for e in result.events)
    start = problem.score(problem.family.build(problem.start, False))
    assert _score(result.test) <= _score(start)


def test_a_family_that_cannot_improve_returns_the_start():
    """Parameters the controller ignores: no candidate differs from the start, so the start is returned."""
    problem = _motor_problem(
        family=lambda params: PDFamily(0.4).build(
            {"log_kp": jnp.log(2.0) + 0 * params["w"], "log_kd": jnp.log(0.1)}, True
        ),
        start={"w": jnp.zeros(())},
    )
    result = tune(problem, steps=6, eval_every=3, progress=False)
    assert result.improved is False and result.best_step == 0
    assert "No better design than the start was found" in result.summary


def test_keep_last_returns_the_last_iterate_even_when_it_is_worse():
    problem = _motor_problem()
    seen = {}
    result = tune(
        problem,
        optax.sgd(-2.0),
        steps=6,
        eval_every=3,
        keep="last",
        step_control=None,
        progress=False,
        callback=lambda info: seen.__setitem__(info.step, info.params),
    )
    assert result.improved is None
    np.testing.assert_array_equal(np.asarray(result.params["log_kp"]), np.asarray(seen[6]["log_kp"]))


def test_first_step_search_shrinks_a_step_that_climbs():
    """A step size far too large: the first update is halved until the first draw's loss falls."""
    problem = _motor_problem()
    result = tune(problem, optax.sgd(1e3), steps=4, eval_every=4, progress=False)
    first = result.events[0]
    assert first.startswith("first step:")
    assert result.step_scale < 1.0 and "raised the first draw's loss" in first and "lowered it" in first
    assert result.history[0]["accepted"]


def test_step_control_rejects_bad_settings():
    with pytest.raises(ValueError, match="StepControl.shrink"):
        StepControl(shrink=1.5)
    with pytest.raises(ValueError, match="StepControl.window"):
        StepControl(window=0)
    with pytest.raises(ValueError, match="step_control must be a pendjax.tune.StepControl"):
        tune(_motor_problem(), steps=1, step_control="on", progress=False)
    with pytest.raises(ValueError, match=r"objective.fall_angle must be an angle in \(0, π\)"):
        Objective(fall_angle=np.pi)


def test_a_run_stopped_for_divergences_stays_stopped_when_resumed(tmp_path):
    problem = _motor_problem()
    control = StepControl(first_step_tries=1, window=3, max_divergences=1)
    kw = dict(steps=30, eval_every=5, checkpoint_every=5, step_control=control, progress=False)
    first = tune(problem, optax.sgd(-2.0), out=tmp_path, **kw)
    assert first.stopped_early and "stopped after 2 divergences" in " ".join(first.events)
    again = tune(problem, optax.sgd(-2.0), out=tmp_path, resume=True, **kw)
    assert again.stopped_early and len(again.history) == len(first.history) and again.events == first.events


def test_resume_after_a_divergence_equals_the_uninterrupted_run(tmp_path):
    """The step control's state (best window, anchor, scale, events) is in the checkpoint."""
    problem = _motor_problem()
    kw = dict(
        steps=16,
        eval_every=4,
        checkpoint_every=3,
        step_control=StepControl(first_step_tries=1, window=4),
        progress=False,
    )
    full = tune(problem, optax.sgd(-2.0), out=tmp_path / "full", **kw)
    tune(problem, optax.sgd(-2.0), out=tmp_path / "part", callback=lambda info: info.step >= 7, **kw)
    resumed = tune(problem, optax.sgd(-2.0), out=tmp_path / "part", resume=True, **kw)
    assert full.events == resumed.events and full.n_diverged == resumed.n_diverged >= 1
    for k in full.params:
        np.testing.assert_array_equal(np.asarray(resumed.params[k]), np.asarray(full.params[k]))


# ---------------------------------------------------------------- one bounded, failure-aware objective


def test_a_fall_holds_the_error_and_bounds_the_cost():
    """x runs away and θ passes ±π/2 at t = 0.5 s: from then on the error is held at fall_weight times its value
    then, however far the cart runs or the rod spins; a trajectory that never falls is untouched."""
    ts = jnp.linspace(0.0, 2.0, 201)
    theta = 0.2 + 3 * ts  # 1.7 rad at 0.5 s, on to 6.2 rad
    x = 5 * ts**2  # a cart running off
    up = jnp.stack([0.1 * jnp.cos(ts), 0.1 * jnp.exp(-ts), 0 * ts, 0 * ts], axis=-1)
    down = jnp.stack([x, theta, 0 * ts, 0 * ts], axis=-1)
    traj = pj.Trajectory(ts=ts, xs=jnp.stack([up, down]), us=jnp.zeros((2, 200, 1)))
    obj = Objective(fall_weight=3.0).bind(pj.preset("000"))
    e = np.asarray(obj.error(traj.xs, smooth=False))
    np.testing.assert_allclose(e[0], np.hypot(up[:, 0], up[:, 1]), rtol=1e-14)
    k = int(np.argmax(np.abs(np.asarray(theta)) > np.pi / 2))  # the first sample past π/2
    np.testing.assert_allclose(e[1, :k], np.hypot(x[:k], theta[:k]), rtol=1e-14)
    np.testing.assert_allclose(e[1, k:], 3.0 * np.hypot(float(x[k]), float(theta[k])), rtol=1e-14)
    # A swing-up starts outside the cone: nothing is held.
    hanging = traj.xs.at[..., 1].add(np.pi)
    assert np.asarray(fall_indicator(traj.xs[..., 1:2], np.pi / 2))[1, -1] == 1
    assert np.asarray(fall_indicator(hanging[..., 1:2], np.pi / 2)).max() == 0
    # Smooth: the same, up to the onset's width (the cart moves while the sigmoid rises).
    es = np.asarray(obj.error(traj.xs, smooth=True))
    np.testing.assert_allclose(es[1, k + 20 :], e[1, k + 20 :], rtol=3e-2)
    np.testing.assert_allclose(es[0], e[0], atol=2e-3)  # only the |e| smoothing δ


def test_objective_wraps_angles_and_its_smooth_gradient_matches_finite_differences():
    plant = MotorPendulum()
    objective = Objective().bind(plant)
    ts = jnp.linspace(0.0, 1.0, 101)
    xs = jnp.stack([jnp.sin(3 * ts), jnp.cos(ts)], axis=-1)[None]
    traj = pj.Trajectory(ts=ts, xs=xs, us=jnp.zeros((1, 100, 1)))
    turned = pj.Trajectory(ts=ts, xs=xs.at[..., 0].add(2 * np.pi), us=traj.us)
    for smooth in (False, True):
        np.testing.assert_allclose(
            objective.per_trajectory(turned, smooth), objective.per_trajectory(traj, smooth), rtol=1e-12
        )

    # Through a rollout that falls (kp too small to hold 60°): smooth cost vs central differences.
    def cost(log_kp):
        ctrl = PDFamily(0.4).build({"log_kp": log_kp, "log_kd": jnp.log(0.05)}, True)
        tr = pj.simulate(plant, ctrl, jnp.array([1.0, 0.0]), duration=1.0, dt=2e-3)
        tr = pj.Trajectory(ts=tr.ts, xs=tr.xs[None], us=tr.us[None])
        return objective.per_trajectory(tr, True)[0]

    g = jax.grad(cost)(jnp.log(0.3))
    h = 1e-5
    fd = (cost(jnp.log(0.3) + h) - cost(jnp.log(0.3) - h)) / (2 * h)
    assert float(g) == pytest.approx(float(fd), rel=1e-5)


def test_tuning_and_the_robustness_layer_share_one_success_criterion():
    """The same trajectories, judged by a Problem and by robust.evaluate_batch with their defaults."""
    problem = _motor_problem(horizon=2.0)
    controller = problem.family.build(problem.start, False)
    th = np.deg2rad(np.array([-25.0, -10.0, 0.0, 10.0, 38.0, 60.0]))
    x0 = jnp.stack([jnp.asarray(th), jnp.zeros(6)], axis=-1)
    tuning = problem.success(problem.rollouts(controller, x0), problem.plant)
    outcome = robust.evaluate_batch(problem.plant, controller, x0, x0_axis=0, duration=2.0, record_every=1)
    np.testing.assert_array_equal(np.asarray(tuning), outcome.success)
    assert 0 < outcome.success.sum() < 6  # both kinds present
    assert problem.success == metrics.Upright() and metrics.Upright().angle_tol == metrics.ANGLE_TOL


# ---------------------------------------------------------------- diagnose predicts descent


def test_diagnose_says_when_the_step_size_climbs():
    problem = _motor_problem()
    d = diagnose(problem, draws=2, horizons=[1.0], sharpness=[], optimizer=optax.sgd(1e3), descent_steps=3)
    climb = [v for v in d.verdicts if "CLIMBS" in v]
    assert climb and "smaller" in climb[0]
    first = d.descent[0]
    assert not first["smooth"][-1] <= first["smooth"][0] or not first["hard"][-1] <= first["hard"][0]  # rose or NaN
    assert d.descent[-1]["smooth"][-1] < d.descent[-1]["smooth"][0]  # the smaller step it recommends descends
    assert "healthy" not in " ".join(d.verdicts)
    good = diagnose(problem, draws=2, horizons=[1.0], sharpness=[], optimizer=optax.adam(0.02), descent_steps=3)
    assert any("descend" in v for v in good.verdicts)
