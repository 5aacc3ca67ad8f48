import os
import subprocess
import sys
import textwrap

import control
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import pendjax as pj
from oracles import saturated_feedback, solve_continuous, solve_sampled
from pendjax.plants import cartpole_000, cartpole_002, cartpole_003, reaction_wheel_004

# (plant, LQR weights or closed-loop poles, R, limit, initial state): saturated at
# the start, stable, and with closed-loop poles slow enough for RK4 at 1 ms.
CASES = {
    "000": (cartpole_000, [-10.0, -11.0, -12.0, -13.0], None, 0.3, [0.0, 0.3, 0.0, 0.0]),
    "002": (cartpole_002, np.diag([1.0, 10.0, 1.0, 1.0]), 0.1, 60.0, [0.2, 0.4, 0.0, 0.0]),
    "003": (cartpole_003, np.diag([10.0, 10.0, 1.0, 1.0]), 1.0, 1.5, [0.0, 0.3, 0.0, 0.0]),
    "004": (
        lambda: reaction_wheel_004(coulomb_sharpness=1.0),
        np.diag([100.0, 1e-3, 1.0, 1e-3]),
        1.0,
        15.0,
        [0.15, 0.0, 0.0, 0.0],
    ),
}


def _case(name):
    make, Q, R, u_max, x0 = CASES[name]
    plant = make()
    A, B = pj.linearize(plant)
    if R is None:
        K = control.acker(np.asarray(A), np.asarray(B), Q)[None, :]
    else:
        K, _, _ = control.lqr(np.asarray(A), np.asarray(B), Q, R)
    controller = pj.StateFeedback(K=jnp.asarray(K), saturation=pj.Clip(u_max))
    return plant, controller, np.asarray(K), u_max, np.asarray(x0)


def _scaled_error(xs, ref):
    """Largest error per state relative to that state's range (at least 1): 1e-7 means 1e-7 of the swing."""
    scale = np.maximum(1.0, np.max(np.abs(ref), axis=0))
    return np.max(np.abs(np.asarray(xs) - ref) / scale)


@pytest.mark.parametrize("name", sorted(CASES))
def test_continuous_rk4_matches_solve_ivp_with_smooth_saturation(name):
    """The law is evaluated at every RK4 stage; scipy evaluates the same law in its vector field."""
    plant, controller, K, u_max, x0 = _case(name)
    controller = controller.replace(saturation=pj.actuators.TanhClip(u_max, 1.0))
    traj = pj.simulate(plant, controller, x0, duration=2.0, dt=1e-3)
    Kx = lambda x: float((K @ x)[0])
    ref = solve_continuous(plant, lambda x: -u_max * np.tanh(Kx(x) / u_max), x0, 2.0, 1e-3)
    assert np.max(np.abs(np.asarray(traj.us))) > 0.5 * u_max  # well into the saturation
    assert _scaled_error(traj.xs, ref) < 1e-7


@pytest.mark.parametrize("name", ["000", "002"])
def test_continuous_rk4_with_hard_saturation_converges_across_the_kinks(name):
    """A hard clip makes the vector field non-smooth: RK4 loses its order in the steps that
    straddle a kink, so 1 ms is accurate to ~1e-5, not 1e-7, and the error shrinks with dt."""
    plant, controller, K, u_max, x0 = _case(name)
    ref = solve_continuous(plant, saturated_feedback(K, u_max), x0, 2.0, 1e-3)
    errors = []
    for dt in (1e-3, 2.5e-4):
        traj = pj.simulate(plant, controller, x0, duration=2.0, dt=dt)
        assert np.max(np.abs(np.asarray(traj.us))) == pytest.approx(u_max)
        errors.append(_scaled_error(traj.xs[:: int(round(1e-3 / dt))], ref))
    assert errors[0] < 1e-4
    assert errors[1] < errors[0] / 3


@pytest.mark.parametrize("name", sorted(CASES))
def test_sampled_rk4_matches_solve_ivp_per_hold_interval(name):
    plant, controller, K, u_max, x0 = _case(name)
    period = 0.01
    traj = pj.simulate(plant, pj.Sampled(controller, period), x0, duration=2.0, dt=1e-3)
    ref = solve_sampled(plant, saturated_feedback(K, u_max), x0, 2.0, period)
    assert np.max(np.abs(np.asarray(traj.us))) == pytest.approx(u_max)
    assert _scaled_error(traj.xs[::10], ref) < 1e-7
    # The input is held: constant within each period.
    us = np.asarray(traj.us).reshape(-1, 10)
    np.testing.assert_array_equal(us, us[:, :1].repeat(10, axis=1))


def test_sampled_horizon_not_a_multiple_of_the_period_is_trimmed():
    plant, controller, *_ = _case("002")
    traj = pj.simulate(plant, pj.Sampled(controller, 0.01), jnp.array([0.0, 0.2, 0, 0]), n_steps=25, dt=1e-3)
    assert traj.xs.shape == (26, 4) and traj.us.shape == (25, 1)


def test_batch_equals_a_python_loop():
    plant, controller, *_ = _case("000")
    x0s = jnp.stack([jnp.array([0.0, th, 0.0, 0.0]) for th in (-0.3, -0.1, 0.05, 0.2, 0.4)])
    batch = pj.simulate_batch(plant, controller, x0s, duration=1.0)
    for i, x0 in enumerate(x0s):
        single = pj.simulate(plant, controller, x0, duration=1.0)
        np.testing.assert_allclose(batch.xs[i], single.xs, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(batch.us[i], single.us, rtol=1e-12, atol=1e-14)


def test_batch_over_plants_and_controllers_equals_a_loop():
    plant, controller, *_ = _case("002")
    masses = [1.5, 2.0, 2.5]
    plants = pj.stack([plant.replace(m=m) for m in masses])
    gains = pj.stack([controller.replace(K=controller.K * s) for s in (0.9, 1.0, 1.1)])
    x0 = jnp.array([0.0, 0.3, 0.0, 0.0])
    batch = pj.simulate_batch(plants, gains, x0, plant_axis=0, controller_axis=0, x0_axis=None, duration=1.0)
    for i, (m, s) in enumerate(zip(masses, (0.9, 1.0, 1.1))):
        single = pj.simulate(plant.replace(m=m), controller.replace(K=controller.K * s), x0, duration=1.0)
        np.testing.assert_allclose(batch.xs[i], single.xs, rtol=1e-12, atol=1e-14)


def test_batch_over_disturbances():
    plant, controller, *_ = _case("000")
    pushes = pj.stack([pj.Pulse(f, 0.1, 0.05) for f in (0.0, 0.1, 0.2)])
    batch = pj.simulate_batch(
        plant, controller, plant.upright(), x0_axis=None, disturbance=pushes, disturbance_axis=0, duration=0.5
    )
    single = pj.simulate(plant, controller, plant.upright(), disturbance=pj.Pulse(0.2, 0.1, 0.05), duration=0.5)
    np.testing.assert_allclose(batch.xs[2], single.xs, rtol=1e-12, atol=1e-14)
    np.testing.assert_array_equal(batch.xs[0], 0.0)


def test_jit_equals_no_jit():
    plant, controller, *_ = _case("004")
    x0 = jnp.array([0.1, 0.0, 0.0, 0.0])
    jitted = pj.simulate(plant, controller, x0, n_steps=40)
    with jax.disable_jit():
        eager = pj.simulate(plant, controller, x0, n_steps=40)
    np.testing.assert_allclose(jitted.xs, eager.xs, rtol=1e-12, atol=1e-13)


@pytest.mark.parametrize("name", sorted(CASES))
def test_float32_agrees_with_float64(name):
    plant, controller, _, _, x0 = _case(name)
    t64 = pj.simulate(plant, controller, x0, duration=2.0)
    t32 = pj.simulate(plant, controller, x0, duration=2.0, dtype=jnp.float32)
    assert t32.xs.dtype == jnp.float32 and t64.xs.dtype == jnp.float64
    scale = np.max(np.abs(np.asarray(t64.xs)), axis=0)
    err = np.max(np.abs(np.asarray(t32.xs, dtype=float) - np.asarray(t64.xs)), axis=0)
    assert np.all(err <= 1e-4 * scale + 1e-6), err / scale


def _cost(plant, controller, x0):
    traj = pj.simulate(plant, controller, x0, duration=1.0)
    return jnp.sum(traj.xs**2) * 1e-3 + jnp.sum(traj.us**2) * 1e-3


@pytest.mark.parametrize("checkpoint", [False, True])
def test_gradients_match_central_differences(checkpoint):
    plant, controller, _, _, x0 = _case("002")
    controller = controller.replace(saturation=pj.SoftplusClip(60.0, 20.0))
    x0 = jnp.asarray(x0)

    def cost(K, m):
        traj = pj.simulate(plant.replace(m=m), controller.replace(K=K), x0, duration=1.0, checkpoint=checkpoint)
        return jnp.sum(traj.xs**2) * 1e-3 + jnp.sum(traj.us**2) * 1e-3

    K0, m0 = controller.K, plant.m
    gK, gm = jax.grad(cost, argnums=(0, 1))(K0, m0)
    for idx in [(0, 0), (0, 1), (0, 3)]:
        h = 1e-6 * max(1.0, abs(float(K0[idx])))
        e = jnp.zeros_like(K0).at[idx].set(h)
        fd = (cost(K0 + e, m0) - cost(K0 - e, m0)) / (2 * h)
        assert float(gK[idx]) == pytest.approx(float(fd), rel=1e-6)
    h = 1e-6
    fd = (cost(K0, m0 + h) - cost(K0, m0 - h)) / (2 * h)
    assert float(gm) == pytest.approx(float(fd), rel=1e-6)


def test_pulse_changes_momentum_by_its_area():
    """Frictionless, unforced: horizontal momentum changes only by ∫ d dt."""
    plant = cartpole_002()
    zero = pj.StateFeedback(K=jnp.zeros((1, 4)))
    x0 = jnp.array([0.0, 2.0, 0.1, 0.5])

    def momentum(x):
        return plant.total_mass * x[2] + plant.m * plant.l * jnp.cos(x[1]) * x[3]

    for disturbance, area in [
        (pj.Pulse(3.0, 0.1, 0.25), 0.75),
        (pj.Impulse(0.4, 0.2, 1e-3), 0.4),
        (pj.Step(2.0, 0.5), 2.0 * 0.5),
    ]:
        traj = pj.simulate(plant, zero, x0, duration=1.0, disturbance=disturbance)
        assert float(momentum(traj.xs[-1]) - momentum(x0)) == pytest.approx(area, rel=1e-9)


def test_controller_with_internal_state_is_integrated_with_the_plant():
    """A continuous integrator state z with ż = θ must equal ∫θ dt of the trajectory."""

    @pj._pytree.pytree_dataclass
    class IntegralProbe(pj.Controller):
        K: jax.Array

        def init(self, x0):
            return jnp.zeros(())

        def output(self, t, x, z):
            return -self.K @ x - 0.1 * z[None]

        def derivative(self, t, x, z, u):
            return x[1]

    plant, controller, K, *_ = _case("002")
    probe = IntegralProbe(K=jnp.asarray(K))
    x0 = jnp.array([0.0, 0.2, 0.0, 0.0])
    traj = pj.simulate(plant, probe, x0, duration=1.0)
    # Reconstruct z from the recorded input and check it against a quadrature of θ.
    z = -(traj.us[:, 0] + (jnp.asarray(K) @ traj.xs[:-1].T)[0]) / 0.1
    theta = np.asarray(traj.xs[:, 1])
    quad = np.concatenate([[0.0], np.cumsum(0.5 * (theta[1:] + theta[:-1]) * 1e-3)])[:-1]
    np.testing.assert_allclose(z, quad, atol=1e-6)


def test_eager_simulate_checks_values_on_the_host_with_the_same_trajectory():
    """An eager simulate with checked values runs the rollout without the in-program poison of invalid
    parameters and (on a CPU) without the finiteness flag, both on the host instead: a third less to compile
    on a first call, issue 26. The trajectory is the one of the program with them, bit for bit; a value the
    program would poison (invalid, or only in float32) keeps them."""
    from pendjax import fastmath
    from pendjax.controllers import as_controller, presets
    from pendjax.signals import Zero
    from pendjax.sim import rollout

    plant, x0 = cartpole_000(), jnp.array([0.0, 0.3, 0.0, 0.2])
    for ctrl, push in (
        (presets.pole_placement_000(-10.0), pj.Pulse(0.5, 0.1, 0.05)),
        (pj.Sampled(presets.pole_placement_000(-12.0), 0.01), None),
    ):
        for dtype in (jnp.float64, jnp.float32):
            parts = [rollout.prepared(obj) for obj in (plant, as_controller(ctrl), Zero() if push is None else push)]
            assert all(p[2] for p in parts)  # valid
            static = dict(
                dtype=jnp.dtype(dtype),
                dt=1e-3,
                n_steps=300,
                method="rk4",
                checkpoint=False,
                save_every=1,
                fast_math=fastmath.switches(),
                node_types=tuple(p[1] for p in parts),
            )
            objs = [p[0] for p in parts]
            lean, none = rollout._simulate_plain(*objs[:2], x0, objs[2], 0.0, poison=False, flag_finite=False, **static)
            full, finite = rollout._simulate_plain(*objs[:2], x0, objs[2], 0.0, poison=True, flag_finite=True, **static)
            assert none is None and bool(finite)
            for name in ("ts", "xs", "us"):
                np.testing.assert_array_equal(getattr(lean, name), getattr(full, name))
            eager = pj.simulate(plant, ctrl, x0, n_steps=300, disturbance=push, dtype=dtype)
            np.testing.assert_array_equal(eager.xs, full.xs)
    assert not rollout._valid(plant.replace(m=-1.0))
    assert not rollout._valid(plant.replace(m=1e-50))  # positive in float64, 0 in a float32 rollout
    assert rollout._valid(plant.replace(m=1e-30))


def test_nonfinite_result_warns():
    plant = cartpole_002()
    # Finite inputs whose rollout overflows (θ̇² of 1e200): a non-finite gain is an error at the boundary instead.
    with pytest.warns(RuntimeWarning, match="NaN or Inf"):
        traj = pj.simulate(
            plant, pj.StateFeedback(K=jnp.zeros((1, 4))), jnp.array([0.0, 0.5, 0.0, 1e200]), duration=0.1
        )
    assert not bool(traj.is_finite())
    with pytest.raises(ValueError, match="StateFeedback.K must be finite"):
        pj.simulate(plant, pj.StateFeedback(K=jnp.array([[jnp.nan, 0.0, 0.0, 0.0]])), jnp.zeros(4), duration=0.1)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(x0=jnp.zeros(3)), r"x0 must have shape \(4,\)"),
        (dict(x0=jnp.array([0.0, jnp.nan, 0, 0])), "x0 must be finite"),
        (dict(dt=0.0), "dt must be a positive"),
        (dict(dt=-1e-3), "dt must be a positive"),
        (dict(duration=-1.0), "duration must be a positive"),
        (dict(duration=1.0, n_steps=10), "exactly one of duration"),
        (dict(n_steps=0, duration=None), "n_steps must be a positive integer"),
        (dict(method="rk45"), "method must be one of"),
        (dict(plant=cartpole_000().replace(m=-1.0)), r"CartPole\.m"),
        (dict(controller=pj.Sampled(pj.StateFeedback(K=jnp.zeros((1, 4))), 0.0105)), "whole multiple of dt"),
        (dict(controller="lqr"), "controller must be a controller"),
        (dict(controller=lambda x: -x[1]), r"wrap it: pendjax\.controllers\.Policy"),
        (dict(plant="000"), "plant must be a plant"),
        (dict(disturbance=3.0), "disturbance must be a signal"),
    ],
)
def test_bad_inputs_raise_clear_errors(kwargs, match):
    args = dict(plant=cartpole_000(), controller=pj.StateFeedback(K=jnp.zeros((1, 4))), x0=jnp.zeros(4), duration=1.0)
    args.update(kwargs)
    plant, controller, x0 = args.pop("plant"), args.pop("controller"), args.pop("x0")
    with pytest.raises(ValueError, match=match):
        pj.simulate(plant, controller, x0, **args)


def test_sampled_period_must_be_positive():
    with pytest.raises(ValueError, match="Sampled.period"):
        pj.Sampled(pj.StateFeedback(K=jnp.zeros((1, 4))), -0.01)


@pytest.mark.parametrize("sampled", [False, True])
def test_save_every_records_a_subsample_of_the_same_trajectory(sampled):
    plant, controller, *_ = _case("002")
    if sampled:
        controller = pj.Sampled(controller, 0.01)
    x0 = jnp.array([0.0, 0.3, 0.0, 0.0])
    full = pj.simulate(plant, controller, x0, n_steps=1000)
    sparse = pj.simulate(plant, controller, x0, n_steps=1000, save_every=50)
    assert sparse.xs.shape == (21, 4) and sparse.us.shape == (20, 1)
    np.testing.assert_allclose(sparse.xs, full.xs[::50], rtol=1e-13, atol=1e-14)
    np.testing.assert_allclose(sparse.us, full.us[::50], rtol=1e-13, atol=1e-14)
    np.testing.assert_allclose(sparse.ts, full.ts[::50], rtol=1e-13)
    final = pj.simulate(plant, controller, x0, n_steps=1000, save_every=1000)
    np.testing.assert_allclose(final.final_state, full.final_state, rtol=1e-13, atol=1e-14)


def test_save_every_must_divide_the_horizon():
    with pytest.raises(ValueError, match="save_every"):
        pj.simulate(cartpole_000(), pj.StateFeedback(K=jnp.zeros((1, 4))), jnp.zeros(4), n_steps=100, save_every=7)


# ------------------------------------------------------------------ batch layout and sharding


def _layout_cases():
    from pendjax.controllers import presets

    cart, wheel = pj.plants.cartpole_000(), pj.plants.reaction_wheel_004()
    x_cart = jnp.array([[0.1 * i, a, 0.0, 0.2] for i, a in enumerate(np.linspace(-0.5, 0.5, 12))])
    x_wheel = jnp.array([[a, 0.0, 0.0, 1.0] for a in np.linspace(-0.3, 0.3, 12)])
    return {
        "cart, shared plant": (cart, presets.pole_placement_000(-10.0), x_cart, {}),
        "cart, batched masses and pushes": (
            cart.replace(m=cart.m * jnp.linspace(0.7, 1.3, 12)),
            presets.pole_placement_000(-12.0),
            x_cart,
            dict(plant_axis=0, disturbance=pj.Pulse(jnp.linspace(0, 1, 12), 0.2, 0.05), disturbance_axis=0),
        ),
        "wheel, smooth limit": (
            wheel,
            presets.up_controller_004().replace(saturation=pj.actuators.TanhClip(50.0, 5.0)),
            x_wheel,
            dict(save_every=10),
        ),
    }


@pytest.mark.parametrize("case", list(_layout_cases()))
def test_component_layout_equals_vmap_layout(case):
    plant, controller, x0, kw = _layout_cases()[case]
    a = pj.simulate_batch(plant, controller, x0, duration=1.0, layout="components", **kw)
    b = pj.simulate_batch(plant, controller, x0, duration=1.0, layout="vmap", **kw)
    for name in ("ts", "xs", "us"):
        assert getattr(a, name).shape == getattr(b, name).shape
        scale = 1.0 + np.max(np.abs(np.asarray(getattr(b, name))))
        assert float(jnp.max(jnp.abs(getattr(a, name) - getattr(b, name)))) < 1e-13 * scale, name


def test_component_layout_gradient_equals_vmap_layout_gradient():
    plant, controller, x0, _ = _layout_cases()["cart, shared plant"]

    def cost(K, layout):
        traj = pj.simulate_batch(plant, controller.replace(K=K), x0, duration=1.0, layout=layout, checkpoint=True)
        return jnp.mean(traj.xs[..., 1] ** 2 + 0.1 * traj.xs[..., 0] ** 2)

    ga, gb = (jax.grad(cost)(controller.K, layout) for layout in ("components", "vmap"))
    np.testing.assert_allclose(ga, gb, rtol=1e-10)


def test_layout_components_refuses_what_it_cannot_do():
    from pendjax.controllers import presets

    plant = pj.plants.cartpole_002()
    x0 = jnp.zeros((4, 4)).at[:, 1].set(0.1)
    with pytest.raises(ValueError, match="not a continuous elementwise law"):
        pj.simulate_batch(plant, pj.Sampled(presets.smc_002(), 1e-3), x0, duration=0.1, layout="components")
    ctrls = pj.stack([presets.pole_placement_000(p) for p in (-5.0, -10.0, -12.0, -15.0)])
    with pytest.raises(ValueError, match="controller must be shared"):
        pj.simulate_batch(pj.plants.cartpole_000(), ctrls, x0, controller_axis=0, duration=0.1, layout="components")
    with pytest.raises(ValueError, match="layout must be one of"):
        pj.simulate_batch(plant, presets.fl_002(), x0, duration=0.1, layout="soa")
    # "auto" falls back to vmap for such laws, with the same results.
    a = pj.simulate_batch(pj.plants.cartpole_000(), ctrls, x0, controller_axis=0, duration=0.1)
    b = pj.simulate_batch(pj.plants.cartpole_000(), ctrls, x0, controller_axis=0, duration=0.1, layout="vmap")
    np.testing.assert_array_equal(a.xs, b.xs)


def test_sharded_rollouts_and_gradients_equal_one_device_ones():
    script = textwrap.dedent("""
        import os
        os.environ["XLA_FLAGS"] = "--xla_force_host_platform_device_count=3"
        import jax
        jax.config.update("jax_enable_x64", True)
        import jax.numpy as jnp, numpy as np
        import pendjax as pj
        from pendjax.controllers import presets
        assert len(jax.local_devices()) == 3
        plant = pj.plants.cartpole_000()
        x0 = jnp.zeros((50, 4)).at[:, 1].set(jnp.linspace(-0.5, 0.5, 50))   # 50: padded to 51
        for layout in ("components",):  # the vmap layout shards below, with batched controllers
            c = presets.pole_placement_000(-10.0)
            a = pj.simulate_batch(plant, c, x0, duration=0.3, shard=True, layout=layout)
            b = pj.simulate_batch(plant, c, x0, duration=0.3, shard=False, layout=layout)
            np.testing.assert_array_equal(a.xs, b.xs)
            def cost(K, shard):
                t = pj.simulate_batch(plant, c.replace(K=K), x0, duration=0.3, shard=shard, checkpoint=True,
                                      layout=layout)
                return jnp.mean(t.xs[..., 1] ** 2)
            g1, g0 = jax.grad(cost)(c.K, True), jax.grad(cost)(c.K, False)
            np.testing.assert_allclose(g1, g0, rtol=1e-12)
        # A batched plant and controller axis shard too.
        ctrls = pj.stack([presets.pole_placement_000(p) for p in np.linspace(-8, -14, 50)])
        plants = plant.replace(m=plant.m * jnp.linspace(0.8, 1.2, 50))
        kw = dict(plant_axis=0, controller_axis=0, duration=0.2)
        np.testing.assert_array_equal(pj.simulate_batch(plants, ctrls, x0, shard=True, **kw).xs,
                                      pj.simulate_batch(plants, ctrls, x0, shard=False, **kw).xs)
        print("identical")
    """)
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    res = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    assert "identical" in res.stdout


def test_bad_shard_argument_is_named():
    with pytest.raises(ValueError, match="shard must be True, False or None"):
        pj.simulate_batch(
            pj.plants.cartpole_000(),
            pj.StateFeedback(K=jnp.zeros((1, 4))),
            jnp.zeros((2, 4)),
            duration=0.01,
            shard="yes",
        )


class _MutableLaw:
    """A user's mutable controller (a plain class, not a frozen dataclass): its gain may change between calls."""

    period = None

    def __init__(self, kp):
        self.kp = kp

    def output(self, t, x, z):
        return -(self.kp * x[1] + 0.5 * x[3]) * jnp.ones(1)


jax.tree_util.register_pytree_node(_MutableLaw, lambda c: ((c.kp,), None), lambda _, ch: _MutableLaw(*ch))


def test_eager_calls_remember_frozen_objects_and_see_a_mutable_controller_change():
    """Checks and device conversions are remembered by identity only for frozen objects: a user's mutable
    controller changed between calls is simulated as it is now; a frozen one gives the same result each call."""

    plant = cartpole_000()
    x0 = jnp.array([0.0, 0.05, 0.0, 0.0])
    law = _MutableLaw(1.0)
    first = pj.simulate(plant, law, x0, duration=0.2).xs
    law.kp = 0.2
    second = pj.simulate(plant, law, x0, duration=0.2).xs
    np.testing.assert_array_equal(second, pj.simulate(plant, _MutableLaw(0.2), x0, duration=0.2).xs)
    assert not np.array_equal(first, second)
    from pendjax.controllers import presets

    frozen = presets.pole_placement_000(-10.0)
    np.testing.assert_array_equal(
        pj.simulate(plant, frozen, x0, duration=0.2).xs, pj.simulate(plant, frozen, x0, duration=0.2).xs
    )
    # Two disturbance classes with the same fields are different programs (PyTreeDef equality ignores types).
    pulse = pj.simulate(plant, frozen, x0, duration=0.2, disturbance=pj.Pulse(0.1, 0.05, 0.01)).xs
    impulse = pj.simulate(plant, frozen, x0, duration=0.2, disturbance=pj.Impulse(0.1, 0.05, 0.01)).xs
    assert not np.array_equal(pulse, impulse)


def test_fold_parameters_agrees_with_the_default_and_follows_the_values():
    """simulate(..., fold_parameters=True) compiles the values in as constants: the same rollout to a few ulp
    per step (the oracle is the default program), one program per set of values (equal values share it, a
    mutable controller changed between calls gets a new one), and inside jit it is the default."""
    from pendjax.controllers import presets
    from pendjax.sim import rollout

    # (plant, controller, x0, disturbance, dtypes): few, since every one compiles two programs.
    cases = [
        (
            cartpole_000(),
            presets.pole_placement_000(-10.0),
            [0.0, 0.3, 0.0, 0.0],
            None,
            ((jnp.float64, 1e-11), (jnp.float32, 2e-4)),
        ),
        (
            reaction_wheel_004(),
            presets.observer_feedback_004(),
            [0.1, 0.0, 0.0, 0.0],
            pj.Pulse(0.2, 0.1, 0.05),
            ((jnp.float64, 1e-11),),
        ),
    ]
    for plant, ctrl, x0, push, dtypes in cases:
        for dtype, rtol in dtypes:
            kw = dict(duration=0.5, disturbance=push, dtype=dtype)
            ref = pj.simulate(plant, ctrl, jnp.asarray(x0), **kw)
            got = pj.simulate(plant, ctrl, jnp.asarray(x0), fold_parameters=True, **kw)
            assert got.xs.dtype == ref.xs.dtype
            scale = 1.0 + np.max(np.abs(np.asarray(ref.xs, float)), axis=0)
            np.testing.assert_allclose(
                np.asarray(got.xs, float) / scale, np.asarray(ref.xs, float) / scale, rtol=0, atol=rtol
            )
            np.testing.assert_allclose(
                np.asarray(got.us, float),
                np.asarray(ref.us, float),
                rtol=rtol,
                atol=rtol * float(np.max(np.abs(np.asarray(ref.us, float)))),
            )

    plant, x0 = cartpole_000(), jnp.array([0.0, 0.2, 0.0, 0.0])
    before = len(rollout._FOLDED)
    a = pj.simulate(plant, presets.pole_placement_000(-9.0), x0, duration=0.2, fold_parameters=True).xs
    b = pj.simulate(plant, presets.pole_placement_000(-9.0), x0, duration=0.2, fold_parameters=True).xs
    assert len(rollout._FOLDED) == before + 1  # equal values, distinct objects: one program
    np.testing.assert_array_equal(a, b)

    law = _MutableLaw(1.0)
    first = pj.simulate(plant, law, x0, duration=0.2, fold_parameters=True).xs
    law.kp = 0.2
    second = pj.simulate(plant, law, x0, duration=0.2, fold_parameters=True).xs
    np.testing.assert_allclose(
        second, pj.simulate(plant, _MutableLaw(0.2), x0, duration=0.2).xs, rtol=1e-12, atol=1e-14
    )
    assert not np.allclose(first, second)

    ctrl = presets.pole_placement_000(-10.0)
    inside = jax.jit(lambda x: pj.simulate(plant, ctrl, x, duration=0.2, fold_parameters=True).xs)(x0)
    np.testing.assert_array_equal(inside, jax.jit(lambda x: pj.simulate(plant, ctrl, x, duration=0.2).xs)(x0))
    with pytest.raises(ValueError, match="fold_parameters=True needs"):
        pj.simulate(plant, _StaticLeafLaw(), x0, duration=0.2, fold_parameters=True)

    # A user's own plant and law (tests/user_rig.py, no pendjax inside): folded eagerly, and inside a jit that
    # traces the plant (concrete state) it is the default program.
    import user_rig

    rig, pd = user_rig.MotorPendulum(), user_rig.PDLaw(kp=3.0, kd=0.5)
    s0 = jnp.array([0.3, 0.0])
    ref = pj.simulate(rig, pd, s0, duration=1.0).xs
    np.testing.assert_allclose(pj.simulate(rig, pd, s0, duration=1.0, fold_parameters=True).xs, ref, rtol=0, atol=1e-12)
    traced = jax.jit(lambda p: pj.simulate(p, pd, s0, duration=1.0, fold_parameters=True).xs)(rig)
    np.testing.assert_allclose(traced, ref, rtol=0, atol=1e-13)


@jax.tree_util.register_pytree_node_class
class _StaticLeafLaw:
    """A law with a static (non-array) leaf: the activation function."""

    period = None

    def __init__(self, act=jnp.tanh):
        self.act = act

    def output(self, t, x, z):
        return -self.act(x[1:2])

    def tree_flatten(self):
        return (self.act,), None

    @classmethod
    def tree_unflatten(cls, aux, children):
        return cls(*children)
