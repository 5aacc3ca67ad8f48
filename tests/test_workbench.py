"""An open workbench: a user's own plant, controller, family, policy and optimiser through everything.

The user's objects live in ``tests/user_rig.py`` (which does not import
pendjax) or here; none subclasses a pendjax class.
"""

import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
from scipy.integrate import solve_ivp

import pendjax as pj
from pendjax import robust
from pendjax.metrics import Upright
from pendjax.tune import Box, Problem, tune

sys.path.insert(0, str(Path(__file__).parent))
import user_rig  # noqa: E402

U_MAX = 0.4
BOX = Box((-0.6, -1.0), (0.6, 1.0))


def _user_problem(**kw):
    family = user_rig.PDFamily(U_MAX)
    plant = user_rig.MotorPendulum()
    settings = dict(
        plant=plant,
        family=family,
        initial_states=BOX,
        start=family.init(kp=1.0, kd=0.05),
        horizon=1.5,
        batch=32,
        test_batch=64,
        input_limit=U_MAX,
        baselines={"hand-tuned PD": family.build(family.init(kp=1.0, kd=0.05), False)},
    )
    settings.update(kw)
    return Problem(**settings)


def test_a_user_plant_and_family_tune_through_the_public_api():
    problem = _user_problem()
    result = tune(problem, steps=40, eval_every=20, progress=False)
    from pendjax.tune.report import compare, verdicts

    rows = compare(result)
    assert set(rows) == {"tuned", "classical (start)", "hand-tuned PD"}
    tuned, hand = rows["tuned"]["metrics"], rows["hand-tuned PD"]["metrics"]
    assert tuned["objective_hard"] < 0.8 * hand["objective_hard"]
    assert tuned["success_rate"] >= hand["success_rate"] and tuned["success_rate"] == 1.0
    assert rows["tuned"]["physical"]["kp"] > 1.0
    assert "tuned beats hand-tuned PD" in verdicts({k: v["metrics"] for k, v in rows.items()})[1]


def test_a_user_plant_and_family_through_pendjax_tune_config_factories(tmp_path, monkeypatch, capsys):
    from pendjax.cli import main
    from pendjax.storage import load_json

    monkeypatch.syspath_prepend(str(Path(__file__).parent))
    (tmp_path / "rig.toml").write_text(
        'plant = "user_rig:make_plant"\nplant_args = { m = 0.2, l = 0.3 }\n'
        'family = "user_rig:make_family"\nfamily_args = { u_max = 0.4 }\ninit = { kp = 1.0, kd = 0.05 }\n'
        "x0_low = [-0.6, -1.0]\nx0_high = [0.6, 1.0]\nhorizon = 1.5\nu_max = 0.4\nbatch = 16\ntest_batch = 32\n"
        "steps = 20\neval_every = 10\n"
    )
    assert main(["tune", "--config", str(tmp_path / "rig.toml"), "--out", str(tmp_path / "run"), "--no-progress"]) == 0
    assert "Tuning user_rig:make_family on plant user_rig:make_plant" in capsys.readouterr().out
    summary = load_json(tmp_path / "run" / "summary.json")
    t, s = summary["comparison"]["tuned"]["metrics"], summary["comparison"]["classical (start)"]["metrics"]
    assert t["objective_hard"] < s["objective_hard"]
    # A typo in a factory is a clear error naming the key, before anything runs.
    (tmp_path / "bad.toml").write_text('plant = "user_rig:make_plnat"\nx0_low = [0, 0]\nx0_high = [0, 0]\n')
    assert main(["tune", "--config", str(tmp_path / "bad.toml"), "--out", str(tmp_path / "bad")]) == 2
    assert "plant: 'user_rig' has no 'make_plnat'" in capsys.readouterr().err


def test_a_duck_typed_plant_and_controller_simulate_linearise_and_batch():
    plant, law = user_rig.MotorPendulum(), user_rig.PDLaw(2.0, 0.1)
    traj = pj.simulate(plant, law, [0.3, 0.0], duration=2.0)
    assert abs(float(traj.xs[-1, 0])) < 1e-3
    A, B = pj.linearize(plant)
    np.testing.assert_allclose(np.asarray(A), [[0, 1], [9.81 / 0.3, -0.01 / (0.2 * 0.09)]], rtol=1e-12)
    np.testing.assert_allclose(np.asarray(B), [[0], [1 / (0.2 * 0.09)]], rtol=1e-12)
    plants = plant.replace(m=jnp.linspace(0.15, 0.25, 8))
    batch = pj.simulate_batch(plants, law, jnp.array([0.3, 0.0]), plant_axis=0, x0_axis=None, duration=2.0)
    for i in (0, 7):
        one = pj.simulate(plant.replace(m=float(plants.m[i])), law, [0.3, 0.0], duration=2.0)
        np.testing.assert_allclose(batch.xs[i], one.xs, rtol=1e-12, atol=1e-14)
    out = robust.evaluate_batch(plant, law, jnp.array([[0.3, 0.0], [1.2, 0.0]]), x0_axis=0, duration=2.0)
    np.testing.assert_array_equal(out.success, [True, False])  # 0.4 N m cannot hold the 0.59 N m of gravity at 1.2 rad
    res = robust.basin(plant, law, theta_range=(-1.2, 1.2), theta_dot_range=(-2, 2), resolution=8, duration=2.0)
    assert 0 < res.area_fraction < 1


def _mlp(key):
    eqx = pytest.importorskip("equinox")
    return eqx.nn.MLP(in_size=4, out_size=1, width_size=8, depth=2, activation=jnp.tanh, key=key)


def test_an_equinox_policy_passes_every_boundary_and_matches_scipy():
    """An equinox MLP keeps its activation as a leaf; filter semantics let it through as it is."""
    mlp = jax.tree.map(lambda a: a.astype(jnp.float64) if isinstance(a, jax.Array) else a, _mlp(jax.random.PRNGKey(0)))
    plant = pj.preset("002")
    K = pj.design.lqr(*pj.linearize(plant), jnp.eye(4), jnp.eye(1)).K
    policy = pj.Policy(lambda x, mlp=mlp: -(K @ x) + mlp(x), saturation=pj.actuators.TanhClip(60.0, 5.0))
    net = pj.Policy(mlp)  # the module itself as the pytree child
    x0 = jnp.array([0.0, 0.2, 0.0, 0.0])
    traj = pj.simulate(plant, policy, x0, duration=2.0)
    f = jax.jit(lambda y: plant.dynamics(y, policy.output(0.0, y, ())))
    ref = solve_ivp(
        lambda t, y: np.asarray(f(jnp.asarray(y))),
        (0.0, 2.0),
        np.asarray(x0),
        method="DOP853",
        rtol=1e-10,
        atol=1e-12,
        t_eval=[2.0],
    )
    np.testing.assert_allclose(np.asarray(traj.xs[-1]), ref.y[:, -1], rtol=1e-7, atol=1e-9)
    x0s = jnp.zeros((6, 4)).at[:, 1].set(jnp.linspace(-0.2, 0.2, 6))
    batch = pj.simulate_batch(plant, net, x0s, duration=0.5)
    np.testing.assert_allclose(batch.xs[2], pj.simulate(plant, net, x0s[2], duration=0.5).xs, rtol=1e-12)
    assert robust.evaluate_batch(plant, policy, x0s, x0_axis=0, duration=2.0).success.shape == (6,)
    eqx = pytest.importorskip("equinox")
    grads = eqx.filter_grad(lambda m: jnp.sum(pj.simulate(plant, pj.Policy(m), x0, duration=0.2).xs[-1] ** 2))(mlp)
    assert all(np.isfinite(np.asarray(g)).all() for g in jax.tree.leaves(grads))


def _residual_pd(m, x):
    """A PD law plus the module's correction (defined once: a fresh lambda per build would recompile)."""
    return m(x / jnp.array([0.5, 2.0])) - 2.0 * x[0] - 0.1 * x[1]


def test_an_equinox_mlp_is_a_family_parameter_and_trains_through_tune():
    """The MLP module itself is the parameter pytree: its arrays are trained, its activation kept."""
    eqx = pytest.importorskip("equinox")
    mlp = jax.tree.map(
        lambda a: a.astype(jnp.float64) if isinstance(a, jax.Array) else a,
        eqx.nn.MLP(in_size=2, out_size=1, width_size=8, depth=1, activation=jnp.tanh, key=jax.random.PRNGKey(1)),
    )

    def family(m, smooth):
        sat = pj.SoftplusClip(U_MAX) if smooth else pj.Clip(U_MAX)
        return pj.Policy(_residual_pd, m, saturation=sat)

    problem = _user_problem(family=family, start=mlp, baselines={}, batch=16, test_batch=32)
    start = problem.evaluate(family(mlp, False))
    result = tune(problem, optax.adam(0.02), steps=10, eval_every=10, progress=False)
    assert isinstance(result.params, eqx.nn.MLP) and result.params.activation is jnp.tanh
    assert not np.allclose(np.asarray(result.params.layers[0].weight), np.asarray(mlp.layers[0].weight))
    assert result.test["objective_hard"] < start["objective_hard"]


@pytest.mark.parametrize("make", [lambda: optax.sgd(0.05), lambda: optax.lbfgs()])
def test_any_optax_transformation_runs_through_tune(make):
    problem = _user_problem(batch=16, test_batch=32)
    start = problem.evaluate(problem.family.build(problem.start, False))["objective_hard"]
    result = tune(problem, make(), steps=8, eval_every=8, progress=False)
    assert result.n_rejected == 0
    assert result.test["objective_hard"] < start


def test_keep_best_returns_the_parameters_best_on_the_validation_draw():
    problem = _user_problem(batch=16, test_batch=32)
    seen = {}
    result = tune(
        problem,
        optax.adam(0.8),
        steps=12,
        eval_every=3,
        keep="best",
        validation_batch=32,
        progress=False,
        callback=lambda info: seen.__setitem__(info.step, info.params),
    )
    evals = [h for h in result.history if "validation" in h]
    assert [h["step"] for h in evals] == [3, 6, 9, 12]
    scores = [(-h["validation"]["success_rate"], h["validation"]["objective_hard"]) for h in evals]
    assert (
        result.best_step
        == evals[int(np.argmin([s[1] if s[0] == min(x[0] for x in scores) else np.inf for s in scores]))]["step"]
    )
    for k in result.params:
        np.testing.assert_array_equal(np.asarray(result.params[k]), np.asarray(seen[result.best_step][k]))
    x_val, _ = problem.validation_set(32)
    x_test, _ = problem.test_set()
    assert not np.allclose(np.asarray(x_val), np.asarray(x_test))  # a separate draw from the test set


def test_success_is_stated_for_any_plant_in_seconds():
    """Both links of the double pendulum count, the wheel angle of 004 does not, and the window is in
    seconds whatever the recording interval."""
    dp = pj.preset("double_pendulum")
    xs = jnp.zeros((2, 1001, 6)).at[1, -100:, 2].set(0.1)  # the second link off upright near the end
    traj = pj.Trajectory(ts=jnp.linspace(0, 1, 1001), xs=xs, us=jnp.zeros((2, 1000, 1)))
    np.testing.assert_array_equal(Upright()(traj, dp), [True, False])
    wheel = pj.preset("004")
    xs = jnp.zeros((1, 1001, 4)).at[0, :, 1].set(50.0).at[0, :, 3].set(20.0)  # the wheel spins: still upright
    assert bool(Upright()(pj.Trajectory(ts=jnp.linspace(0, 1, 1001), xs=xs, us=jnp.zeros((1, 1000, 1))), wheel)[0])
    plant, law = pj.preset("000"), pj.controllers.presets.pole_placement_000(-10.0)
    x0 = jnp.array([[0.0, 0.3, 0.0, 0.0], [0.0, 0.55, 0.0, 0.0]])
    fine = pj.simulate_batch(plant, law, x0, duration=1.0)
    coarse = pj.simulate_batch(plant, law, x0, duration=1.0, save_every=10)
    crit = Upright(angle_tol=0.02, window=0.3)
    np.testing.assert_array_equal(crit(fine, plant), crit(coarse, plant))
    # Settling, from the same band: the first time after which |θ| < 0.02 and |θ̇| < 0.5 hold to the end.
    t_settle = np.asarray(crit.settling_time(fine, plant))
    for i in range(2):
        xs, ts = np.asarray(fine.xs[i]), np.asarray(fine.ts[i])
        inside = (np.abs(xs[:, 1]) < 0.02) & (np.abs(xs[:, 3]) < 0.5)
        outside = np.flatnonzero(~inside)
        assert t_settle[i] == (np.inf if outside[-1] == len(ts) - 1 else ts[outside[-1] + 1])
    with pytest.raises(ValueError, match="declares no angle_indices"):
        Upright().indices(type("Bare", (), {"dynamics": lambda s, x, u, d=0: x, "state_dim": 2, "input_dim": 1})())


def test_problem_errors_name_what_is_wrong_before_anything_compiles():
    family = user_rig.PDFamily(U_MAX)
    with pytest.raises(ValueError, match=r"initial_states: the box needs 2 bounds"):
        _user_problem(initial_states=Box((0, 0, 0), (1, 1, 1)))
    with pytest.raises(ValueError, match=r"sampler must return shape \(n, 2\)"):
        _user_problem(initial_states=lambda key, n: jnp.zeros((n, 3)))
    with pytest.raises(ValueError, match="family must be a controller family"):
        _user_problem(family=42)
    with pytest.raises(ValueError, match="plant spreads: MotorPendulum has no field 'mass'"):
        _user_problem(plants={"mass": 0.1})
    with pytest.raises(ValueError, match=r"start: give the initial parameters"):
        Problem(plant=user_rig.MotorPendulum(), family=lambda p: family.build(p, False), initial_states=BOX)
    with pytest.raises(ValueError, match="optimizer must be an optax"):
        tune(_user_problem(), "adam", steps=2)
