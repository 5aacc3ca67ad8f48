"""Integrators as objects (issue 26, item 2): RK4() and Euler(), a user's own, and the names kept for compatibility."""

import dataclasses
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import pendjax as pj
from pendjax.controllers import presets
from pendjax.plants import cartpole_000
from pendjax.sim import RK4, Euler, as_integrator
from pendjax.sim.integrators import BUILTIN, INTEGRATORS, euler_step, rk4_step


@dataclasses.dataclass(frozen=True)
class Heun:
    """A user's integrator, written against the protocol alone: the explicit trapezoidal rule (2nd order)."""

    def step(self, f, t, y, dt):
        k1, aux = f(t, y)
        k2, _ = f(t + dt, jax.tree.map(lambda yi, ki: yi + dt * ki, y, k1))
        return jax.tree.map(lambda yi, a, b: yi + 0.5 * dt * (a + b), y, k1, k2), aux


def _loop():
    return cartpole_000(), presets.pole_placement_000(-10.0), jnp.array([0.0, 0.3, 0.0, 0.0])


def test_objects_are_hashable_equal_by_value_and_carry_their_stability_limits():
    assert RK4() == RK4() and hash(RK4()) == hash(RK4()) and RK4() != Euler()
    assert as_integrator("rk4") == RK4() and as_integrator("euler") == Euler()
    assert as_integrator(RK4()) == RK4()
    assert RK4.stability_limit == 2.785 and Euler.stability_limit == 2.0
    assert RK4().imaginary_stability_limit == 2.828 and Euler().imaginary_stability_limit == 0.0
    # The stability limit is where |R(z)| = 1 on the negative real axis for RK4's stability polynomial.
    z = -RK4.stability_limit
    assert abs(abs(1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24) - 1.0) < 2e-3
    z = 1j * RK4.imaginary_stability_limit
    assert abs(abs(1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24) - 1.0) < 2e-3
    assert {name: type(obj) for name, obj in BUILTIN.items()} == {"rk4": RK4, "euler": Euler}
    # The step functions and the name table stay importable, and the table bridges objects to their step.
    assert INTEGRATORS["rk4"] is rk4_step and INTEGRATORS["euler"] is euler_step
    assert sorted(INTEGRATORS) == ["euler", "rk4"] and RK4() not in INTEGRATORS
    heun = Heun()
    assert INTEGRATORS[heun] == heun.step
    with pytest.raises(KeyError):
        INTEGRATORS["rk45"]


def test_the_object_and_the_name_give_the_same_trajectory_bit_for_bit():
    plant, ctrl, x0 = _loop()
    push = pj.Pulse(0.5, 0.1, 0.05)
    for name, obj in (("rk4", RK4()), ("euler", Euler())):
        by_name = pj.simulate(plant, ctrl, x0, n_steps=300, disturbance=push, method=name)
        by_object = pj.simulate(plant, ctrl, x0, n_steps=300, disturbance=push, method=obj)
        for field in ("ts", "xs", "us"):
            np.testing.assert_array_equal(getattr(by_object, field), getattr(by_name, field))
    x0s = jnp.zeros((8, 4)).at[:, 1].set(jnp.linspace(-0.3, 0.3, 8))
    for layout in ("components", "vmap"):
        a = pj.simulate_batch(plant, ctrl, x0s, n_steps=200, method="rk4", layout=layout)
        b = pj.simulate_batch(plant, ctrl, x0s, n_steps=200, method=RK4(), layout=layout)
        np.testing.assert_array_equal(a.xs, b.xs)
        np.testing.assert_array_equal(a.us, b.us)


def test_name_and_object_share_one_compiled_program():
    plant, ctrl, x0 = _loop()
    pj.simulate(plant, ctrl, x0, n_steps=123, method="rk4")
    with pj.count_compiles() as counted:
        pj.simulate(plant, ctrl, x0, n_steps=123, method=RK4())
        pj.simulate(plant, ctrl, x0, n_steps=123, method=as_integrator("rk4"))
    assert counted.n == 0


def test_a_users_integrator_gives_a_rollout_of_its_order():
    """Heun, written in this file against the protocol alone: single, batched (both layouts) and under grad,
    second order (halving dt quarters the error against RK4 at a fine step)."""
    plant, ctrl, x0 = _loop()
    ctrl = pj.StateFeedback(K=ctrl.K)  # smooth loop (no clip): the orders show cleanly
    ref = pj.simulate(plant, ctrl, x0, duration=0.2, dt=1e-4, method=RK4()).xs[-1]
    errors = []
    for dt in (4e-3, 2e-3):
        traj = pj.simulate(plant, ctrl, x0, duration=0.2, dt=dt, method=Heun())
        assert traj.xs.shape == (int(round(0.2 / dt)) + 1, 4) and bool(traj.is_finite())
        errors.append(float(jnp.max(jnp.abs(traj.xs[-1] - ref))))
    assert 3.0 < errors[0] / errors[1] < 5.0, errors

    x0s = jnp.zeros((6, 4)).at[:, 1].set(jnp.linspace(-0.2, 0.2, 6))
    single = [pj.simulate(plant, ctrl, x, n_steps=100, method=Heun()).xs for x in x0s]
    for layout in ("components", "vmap"):
        batch = pj.simulate_batch(plant, ctrl, x0s, n_steps=100, method=Heun(), layout=layout)
        np.testing.assert_allclose(batch.xs, np.stack(single), rtol=1e-13, atol=1e-15)

    def cost(K, method):
        return jnp.sum(pj.simulate(plant, ctrl.replace(K=K), x0, n_steps=100, method=method).xs[:, 1] ** 2)

    g_heun = jax.grad(cost)(ctrl.K, Heun())
    g_rk4 = jax.grad(cost)(ctrl.K, RK4())
    assert bool(jnp.all(jnp.isfinite(g_heun)))
    np.testing.assert_allclose(g_heun, g_rk4, rtol=1e-3)


def test_a_users_integrator_at_a_large_step_gives_no_rk4_warning():
    """The step-size warning knows the shipped methods' limits; a user's own is not judged by RK4's."""
    plant, ctrl, x0 = _loop()
    with pytest.warns(pj.sim.StepSizeWarning), warnings.catch_warnings():
        warnings.filterwarnings("ignore", "simulate: the trajectory contains NaN")  # the loop diverges
        pj.simulate(plant, ctrl, x0, duration=3.0, dt=0.3, method=RK4())
    with warnings.catch_warnings():
        warnings.simplefilter("error", pj.sim.StepSizeWarning)
        warnings.filterwarnings("ignore", "simulate: the trajectory contains NaN")
        pj.simulate(plant, ctrl, x0, duration=3.0, dt=0.3, method=Heun())


@pytest.mark.parametrize(
    "method, match",
    [
        ("rk45", r"method must be one of \['euler', 'rk4'\], got 'rk45'"),
        ("RK4", r"method must be one of .* got 'RK4'"),
        (None, r"method must be one of .* got None"),
        (rk4_step, r"method must be one of .*an integrator object with a step"),
        (RK4, r"method must be one of .*got <class"),  # the class, not an instance
    ],
)
def test_bad_methods_are_named_with_the_allowed_values(method, match):
    plant, ctrl, x0 = _loop()
    with pytest.raises(ValueError, match=match):
        pj.simulate(plant, ctrl, x0, duration=0.1, method=method)
    with pytest.raises(ValueError, match=match):
        pj.simulate_batch(plant, ctrl, jnp.stack([x0, x0]), duration=0.1, method=method)


def test_an_unhashable_integrator_is_refused_with_the_reason():
    @dataclasses.dataclass  # not frozen: no __hash__
    class Mutable:
        def step(self, f, t, y, dt):
            return euler_step(f, t, y, dt)

    plant, ctrl, x0 = _loop()
    with pytest.raises(ValueError, match="method: the integrator Mutable must be hashable"):
        pj.simulate(plant, ctrl, x0, duration=0.1, method=Mutable())
