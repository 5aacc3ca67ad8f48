import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import pendjax as pj
from oracles import params_of
from pendjax import robust
from pendjax.controllers import presets
from pendjax.plants import cartpole_000

CTRL = presets.pole_placement_000(-10.0)
X0 = jnp.array([0.0, np.deg2rad(30.0), 0.0, 0.0])


def test_vmapped_monte_carlo_equals_a_python_loop_over_the_same_draws():
    plant = cartpole_000()
    x0 = jnp.array([0.0, np.deg2rad(34.0), 0.0, 0.0])  # near the edge: the spread decides
    mc = robust.monte_carlo(
        plant, CTRL, x0, spreads={"m": 0.3, "l": 0.3}, n=24, key=jax.random.PRNGKey(3), duration=2.0, chunk_size=10
    )
    assert 0.0 < mc.success_rate < 1.0  # the spread matters at 30°
    for i in range(24):
        p = plant.replace(m=float(mc.parameters["m"][i]), l=float(mc.parameters["l"][i]))
        traj = pj.simulate(p, CTRL, x0, duration=2.0, save_every=10)
        assert _upright_numpy(traj.xs, 1, 3, 50) == bool(mc.outcome.success[i])
        np.testing.assert_allclose(mc.outcome.final_state[i], traj.final_state, rtol=1e-9, atol=1e-11)
    assert mc.worst[0]["success"] is False and set(mc.worst[0]) >= {"m", "l", "angle_itae"}


def test_monte_carlo_bad_spreads():
    with pytest.raises(ValueError, match="no field 'mass'"):
        robust.monte_carlo(cartpole_000(), CTRL, X0, spreads={"mass": 0.1}, n=4)
    with pytest.raises(ValueError, match=r"spreads\['m'\]"):
        robust.monte_carlo(cartpole_000(), CTRL, X0, spreads={"m": -0.1}, n=4)


def test_basin_of_the_000_design_agrees_with_scipy_at_sampled_points():
    plant = cartpole_000()
    res = robust.basin(
        plant,
        CTRL,
        theta_range=(-1.2, 1.2),
        theta_dot_range=(-8.0, 8.0),
        resolution=(13, 11),
        duration=3.0,
        chunk_size=64,
    )
    assert 0.1 < res.area_fraction < 0.9 and res.area > 0
    p, rhs = params_of(plant)
    K = np.asarray(CTRL.K)[0]
    rng = np.random.default_rng(0)
    picks = rng.choice(res.success.size, size=12, replace=False)
    for flat in picks:
        j, i = np.unravel_index(flat, res.success.shape)
        x0 = np.array([0.0, res.theta[i], 0.0, res.theta_dot[j]])
        sol = solve_ivp(
            lambda t, x: rhs(p, x, float(np.clip(-(K @ x), -0.45, 0.45))),
            (0, 3.0),
            x0,
            method="DOP853",
            rtol=1e-10,
            atol=1e-12,
            dense_output=True,
        )
        tail = sol.sol(np.linspace(2.5, 3.0, 51))
        wrapped = (tail[1] + np.pi) % (2 * np.pi) - np.pi
        ok = bool(np.all(np.abs(wrapped) < 0.05) and np.all(np.abs(tail[3]) < 0.5))
        assert ok == bool(res.success[j, i]), (res.theta[i], res.theta_dot[j])


def _upright_numpy(xs, ia, ir, window):
    """The success rule, written out independently: finite, and |wrap θ| < 2°, |θ̇| < 0.5 over the last samples."""
    xs = np.asarray(xs)
    tail = xs[-window:]
    wrapped = (tail[:, ia] + np.pi) % (2 * np.pi) - np.pi
    return bool(
        np.all(np.isfinite(xs)) and np.all(np.abs(wrapped) < np.deg2rad(2.0)) and np.all(np.abs(tail[:, ir]) < 0.5)
    )


def test_disturbance_margins_are_bracketed_by_separate_rollouts():
    plant = cartpole_000()
    ctrls = pj.stack([presets.pole_placement_000(p) for p in (-5.0, -10.0, -15.0)])
    m = robust.disturbance_margin(
        plant, ctrls, plant.upright(), kind="pulse", high=2.0, iterations=10, controller_axis=0, duration=3.0
    )
    assert np.all(m.bracketed)
    for i, pole in enumerate((-5.0, -10.0, -15.0)):
        for mag, should in ((m.survives[i], True), (m.fails[i], False)):
            traj = pj.simulate(
                plant,
                presets.pole_placement_000(pole),
                plant.upright(),
                duration=3.0,
                disturbance=pj.Pulse(float(mag), 0.5, 0.1),
                save_every=10,
            )
            assert _upright_numpy(traj.xs, 1, 3, 50) == should, (pole, mag)
        assert m.fails[i] - m.survives[i] <= 2.0 / 16 / 2**10 + 1e-12


def test_margin_is_the_recovering_interval_from_zero_not_an_island():
    """004's full-observer loop under |u| ≤ 50 recovers from θ_p = 0.2 and from 1.5 rad (after a
    swing it is caught) but not from 0.3: the margin is the interval that starts at 0."""
    wheel = pj.plants.reaction_wheel_004()
    law = presets.observer_feedback_004().replace(saturation=pj.Clip(50.0))
    m = robust.initial_margin(wheel, law, high=3.0, iterations=6, duration=4.0)
    assert m.bracketed[0] and m.survives[0] < m.fails[0] < 0.3
    probes = np.array([0.25, 0.5, 0.75, 1.0]) * m.survives[0]
    traj = pj.simulate_batch(
        wheel, law, jnp.array([[a, 0.0, 0.0, 0.0] for a in [*probes, m.fails[0], 1.5]]), duration=4.0, save_every=10
    )
    ok = [_upright_numpy(xs, 0, 2, 50) for xs in np.asarray(traj.xs)]
    assert all(ok[:4]) and not ok[4]
    assert ok[5]  # the island a plain bisection on [0, 3] would have reported


def _program_bytes(batch, n_steps, layout="components"):
    """Argument + output + temporary bytes of the compiled batched rollout (XLA's own accounting),
    in the layout ``simulate_batch`` picks for this case, on one device."""
    from pendjax.signals import Zero
    from pendjax.sim.batch import _batch_jit

    x0 = jax.ShapeDtypeStruct((batch, 4), jnp.float64)
    compiled = _batch_jit.lower(
        cartpole_000(),
        CTRL,
        x0,
        Zero(),
        0.0,
        axes=(None, None, 0, None),
        dtype=jnp.dtype("float64"),
        dt=1e-3,
        n_steps=n_steps,
        method="rk4",
        checkpoint=False,
        save_every=1,
        fast_math=(True, True),
        shards=1,
        layout=layout,
    ).compile()
    m = compiled.memory_analysis()
    return m.argument_size_in_bytes + m.output_size_in_bytes + m.temp_size_in_bytes


def test_chunked_evaluation_of_a_million_rollouts_in_bounded_memory():
    """10⁶ rollouts of 100 steps with every state recorded. Unchunked, the compiled program
    would hold 1e6 × 101 × 4 × 8 B = 3.2 GB of trajectories; chunked, each program call holds
    one chunk's worth whatever the total, and the 10⁶ results equal an unchunked slice."""
    n, chunk = 1_000_000, 16_384
    full, per_chunk = _program_bytes(n, 100), _program_bytes(chunk, 100)
    assert full > 3.2e9 and per_chunk < full / 50
    x0 = jnp.zeros((n, 4)).at[:, 1].set(jnp.linspace(-0.5, 0.5, n))
    out = robust.evaluate_batch(
        cartpole_000(), CTRL, x0, x0_axis=0, duration=0.1, dt=1e-3, chunk_size=chunk, record_every=1, window_s=0.02
    )
    assert out.success.shape == (n,) and out.final_state.shape == (n, 4)
    ref = robust.evaluate_batch(
        cartpole_000(),
        CTRL,
        x0[123_000:123_100],
        x0_axis=0,
        duration=0.1,
        dt=1e-3,
        chunk_size=1000,
        record_every=1,
        window_s=0.02,
    )
    np.testing.assert_allclose(out.final_state[123_000:123_100], ref.final_state, rtol=1e-12)


def test_sharded_evaluation_equals_unsharded_with_4_host_devices(tmp_path):
    script = textwrap.dedent("""
        import os
        os.environ["XLA_FLAGS"] = "--xla_force_host_platform_device_count=4"
        import jax
        jax.config.update("jax_enable_x64", True)
        import jax.numpy as jnp, numpy as np
        from pendjax import robust
        from pendjax.controllers import presets
        from pendjax.plants import cartpole_000
        assert len(jax.devices()) == 4
        x0 = jnp.zeros((64, 4)).at[:, 1].set(jnp.linspace(-0.6, 0.6, 64))
        kw = dict(x0_axis=0, duration=1.0, chunk_size=32)
        a = robust.evaluate_batch(cartpole_000(), presets.pole_placement_000(-10.0), x0, shard=True, **kw)
        b = robust.evaluate_batch(cartpole_000(), presets.pole_placement_000(-10.0), x0, shard=False, **kw)
        np.testing.assert_array_equal(a.success, b.success)
        np.testing.assert_array_equal(a.final_state, b.final_state)
        print("identical", int(a.success.sum()))
    """)
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    res = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    assert "identical" in res.stdout


def test_sampling_sweep_of_the_predictive_controller():
    plant = pj.plants.cartpole_003()
    res = robust.sampling_sweep(
        plant,
        lambda T0: presets.predictive_003(period=T0, horizon=10, lam=0.1),
        [0.05, 0.01],
        jnp.array([[0.0, 0.05, 0.0, 0.0]]),
        duration=3.0,
    )
    assert res[0.05]["success_rate"] == 1.0 and res[0.01]["success_rate"] == 0.0


def test_any_callable_success_criterion_gives_the_same_angle_itae_as_upright():
    """success= may be any function (traj, plant) -> bool per rollout; the angle ITAE is then the plant's angles'
    (it failed with an AttributeError: the summary asked the criterion for its angle indices)."""
    x0 = jnp.zeros((6, 4)).at[:, 1].set(jnp.linspace(-0.3, 0.3, 6))
    kw = dict(x0_axis=0, duration=0.5, dt=1e-3)
    ref = robust.evaluate_batch(cartpole_000(), CTRL, x0, **kw)
    mine = robust.evaluate_batch(
        cartpole_000(), CTRL, x0, success=lambda traj, plant: jnp.abs(traj.xs[..., -1, 1]) < 0.5, **kw
    )
    np.testing.assert_array_equal(mine.angle_itae, ref.angle_itae)
    assert mine.success.all() and mine.success.shape == (6,)
