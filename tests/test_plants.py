import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import pendjax as pj
from oracles import params_of
from pendjax.plants import (
    FRAME_000,
    FRAME_002,
    FRAME_004,
    CartPole,
    cartpole_000,
    cartpole_002,
    cartpole_003,
    reaction_wheel_004,
)


def test_000_linearisation_gives_the_documents_numbers():
    A, B = pj.linearize(cartpole_000())
    A_doc, B_doc = FRAME_000.system_to_doc(A, B)
    # Document (14): A[ẍ,θ] = 22.89, A[θ̈,θ] = 350.36, B = (82.30, 881.83), in its sign of θ.
    for got, want in [(A_doc[2, 1], 22.89), (A_doc[3, 1], 350.36), (B_doc[2, 0], 82.30), (B_doc[3, 0], 881.83)]:
        assert float(got) == pytest.approx(want, rel=5e-4)
    # And the document's closed forms (13).
    m0, m1, l1, g = 0.0027, 0.0378, 0.14, 9.81
    assert float(A_doc[2, 1]) == pytest.approx(3 * g * m1 / (4 * m0 + m1), rel=1e-12)
    assert float(A_doc[3, 1]) == pytest.approx(6 * g * (m0 + m1) / (l1 * (4 * m0 + m1)), rel=1e-12)
    assert float(B_doc[2, 0]) == pytest.approx(4 / (4 * m0 + m1), rel=1e-12)
    assert float(B_doc[3, 0]) == pytest.approx(6 / (l1 * (4 * m0 + m1)), rel=1e-12)
    # Our own frame has the opposite sign of θ: the coupling terms flip.
    assert float(A[2, 1]) < 0 and float(B[3, 0]) < 0


def test_002_linearisation_matches_the_analytic_one():
    M, m, L, g = 6.0, 2.0, 1.0, 9.81
    A, B = pj.linearize(cartpole_002())
    A_doc, B_doc = FRAME_002.system_to_doc(A, B)  # (θ, θ̇, x, ẋ)
    A_ref = np.array([[0, 1, 0, 0], [(M + m) * g / (M * L), 0, 0, 0], [0, 0, 0, 1], [-m * g / M, 0, 0, 0]])
    B_ref = np.array([[0], [-1 / (M * L)], [0], [1 / M]])
    np.testing.assert_allclose(A_doc, A_ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(B_doc, B_ref, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize(
    "make",
    [
        cartpole_000,
        cartpole_003,
        lambda: cartpole_002().replace(f_c=0.3, f_p=0.01, force_per_velocity=-0.2),
        reaction_wheel_004,
        lambda: reaction_wheel_004().replace(viscous=0.01, coulomb=0.002, coulomb_sharpness=50.0),
        pj.plants.double_pendulum_cart,
        lambda: pj.plants.double_pendulum_cart().replace(f_c=0.1, f1=0.01, f2=0.02, links="points"),
    ],
)
def test_closed_form_linear_model_equals_the_jacobian(make):
    """linear_model() (numpy, what the simulator's step-size check reads) is linearize's jacfwd, to rounding."""
    plant = make()
    A, B = plant.linear_model()
    A_ref, B_ref = pj.linearize(plant)
    np.testing.assert_allclose(A, np.asarray(A_ref), rtol=1e-12, atol=1e-12 * np.abs(A).max())
    np.testing.assert_allclose(B, np.asarray(B_ref), rtol=1e-12, atol=1e-12 * np.abs(B).max())


def test_002_nonlinear_model_equals_the_documents_h_and_g():
    """Document (17), (18), (38): θ̈ = h(x) + g(x) u and the cart's ẍ, at random states."""
    M, m, L, g = 6.0, 2.0, 1.0, 9.81
    plant = cartpole_002()
    rng = np.random.default_rng(0)
    for _ in range(20):
        th, thd, xd, u = rng.uniform(-3, 3), rng.uniform(-5, 5), rng.uniform(-2, 2), rng.uniform(-50, 50)
        s, c = np.sin(th), np.cos(th)
        den = M + m * s**2
        h = ((M + m) * g * s - m * L * s * c * thd**2) / (den * L)
        gx = -c / (den * L)
        xdd = (-m * g * c * s + m * L * s * thd**2) / den + u / den
        f = plant.dynamics(jnp.array([0.3, th, xd, thd]), jnp.array([u]))
        assert float(f[3]) == pytest.approx(h + gx * u, rel=1e-12, abs=1e-12)
        assert float(f[2]) == pytest.approx(xdd, rel=1e-12, abs=1e-12)


def test_004_linearises_to_the_documents_A_and_B():
    plant = reaction_wheel_004(viscous=0.0, coulomb=0.0)
    A, B = pj.linearize(plant)
    A_doc, B_doc = FRAME_004.system_to_doc(A, B)
    a = 8.3**2
    A_ref = np.array([[0, 1, 0, 0], [a, 0, 0, 0], [0, 0, 0, 1], [0, 0, 0, 0]])
    np.testing.assert_allclose(A_doc, A_ref, atol=1e-12)
    np.testing.assert_allclose(B_doc[:, 0], [0, -0.87, 0, 163], rtol=1e-12)
    assert float(plant.a) == pytest.approx(68.89)
    # The script's later a = 8.8² is one argument away.
    A2, _ = pj.linearize(reaction_wheel_004(a=8.8**2, viscous=0.0, coulomb=0.0))
    assert float(A2[2, 0]) == pytest.approx(8.8**2)


def test_004_viscous_friction_enters_the_linearisation_on_the_relative_speed():
    plant = reaction_wheel_004(viscous=0.008, coulomb=0.0)
    A, _ = pj.linearize(plant)
    bv = 0.008
    # θ̈_r = (u - bv (θ̇_r - θ̇_p)) / J_r
    assert float(A[3, 3]) == pytest.approx(-bv / plant.J_r)
    assert float(A[3, 2]) == pytest.approx(bv / plant.J_r)


@pytest.mark.parametrize(
    "make", [cartpole_000, cartpole_002, cartpole_003, lambda: reaction_wheel_004(coulomb_sharpness=50.0)]
)
def test_dynamics_equal_the_independent_numpy_model(make):
    plant = make()
    p, rhs = params_of(plant)
    rng = np.random.default_rng(1)
    for _ in range(10):
        x = rng.normal(size=4) * [0.5, 2.0, 1.0, 3.0]
        u, d = rng.normal(), rng.normal()
        np.testing.assert_allclose(
            plant.dynamics(jnp.asarray(x), jnp.array([u]), d), rhs(p, x, u, d), rtol=1e-11, atol=1e-11
        )


def test_equilibria_are_equilibria():
    for plant in (cartpole_000(), cartpole_002(), cartpole_003(), reaction_wheel_004()):
        for name, x in plant.equilibria().items():
            np.testing.assert_allclose(plant.dynamics(x, jnp.zeros(1)), 0.0, atol=1e-12, err_msg=name)
        assert float(plant.energy(plant.upright())) == 0.0
        assert float(plant.energy(plant.hanging())) < 0.0


def test_003_pendulum_energy_hanging_is_minus_two_mgl():
    plant = cartpole_003()
    assert float(plant.pendulum_energy(plant.hanging())) == pytest.approx(-2 * plant.m * plant.g * plant.l)


def _free_rollout(plant, x0, seconds, dt=1e-3):
    zero = pj.StateFeedback(K=jnp.zeros((1, 4)))
    return pj.simulate(plant, zero, jnp.asarray(x0), duration=seconds, dt=dt)


@pytest.mark.parametrize("make", [cartpole_000, cartpole_002, lambda: reaction_wheel_004(viscous=0, coulomb=0)])
def test_unforced_frictionless_energy_is_conserved(make):
    plant = make()
    x0 = jnp.array([0.0, 2.5, 0.3, 1.0])
    # RK4 energy drift is O(dt⁴); 0.25 ms keeps it well under 1e-8 for the fast 000 rod.
    traj = _free_rollout(plant, x0, 10.0, dt=2.5e-4)
    E = jax.vmap(plant.energy)(traj.xs)
    scale = abs(float(E[0]))
    assert scale > 0
    assert float(jnp.max(jnp.abs(E - E[0]))) / scale < 1e-8


def test_energy_never_increases_with_friction():
    plant = cartpole_003()  # pivot friction and motor back-EMF, input 0
    traj = _free_rollout(plant, [0.0, 2.0, 0.5, 0.0], 10.0)
    E = np.asarray(jax.vmap(plant.energy)(traj.xs))
    assert E[-1] < E[0] - 1e-3  # it does dissipate
    assert np.all(np.diff(E) <= 1e-12 * abs(E[0]))
    wheel = reaction_wheel_004(coulomb_sharpness=100.0)
    traj = _free_rollout(wheel, [2.0, 0.0, 0.0, 30.0], 5.0)
    E = np.asarray(jax.vmap(wheel.energy)(traj.xs))
    assert E[-1] < E[0]
    assert np.all(np.diff(E) <= 1e-12 * abs(E[0]))


def test_derived_quantities_follow_the_parameters():
    plant = cartpole_000()
    heavier = plant.replace(m=2 * plant.m)
    assert float(heavier.pivot_inertia) == pytest.approx(plant.J + 2 * plant.m * plant.l**2)
    assert float(heavier.total_mass) == pytest.approx(plant.M + 2 * plant.m)
    wheel = reaction_wheel_004()
    assert float(wheel.replace(J_p=2 * wheel.J_p).b_p) == pytest.approx(float(wheel.b_p) / 2)
    assert float(wheel.replace(J_p=2 * wheel.J_p).a) == pytest.approx(float(wheel.a) / 2)


def test_gradients_flow_to_every_parameter():
    for plant in (cartpole_003(), reaction_wheel_004(coulomb_sharpness=10.0)):
        x = jnp.array([0.1, 0.4, -0.3, 0.7])
        grads = jax.grad(lambda p: jnp.sum(p.dynamics(x, jnp.array([0.2])) ** 2))(plant)
        for f in dataclasses.fields(plant):
            if f.metadata.get("static"):
                continue
            g = getattr(grads, f.name)
            assert np.isfinite(g) and g != 0.0, f.name


def test_plants_are_pytrees_under_jit_and_vmap():
    plants = pj.stack([cartpole_000(), cartpole_000().replace(m=0.05)])
    x = jnp.array([0.0, 0.2, 0.0, 0.0])
    out = jax.jit(jax.vmap(lambda p: p.dynamics(x, jnp.zeros(1))))(plants)
    assert out.shape == (2, 4)
    assert not np.allclose(out[0], out[1])
    back = pj.unstack(plants)
    assert float(back[1].m) == pytest.approx(0.05)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(M=-1.0), "M"),
        (dict(m=0.0), "m"),
        (dict(l=-0.1), "l"),
        (dict(J=-1e-3), "J"),
        (dict(f_c=-0.1), "f_c"),
        (dict(f_p=-1.0), "f_p"),
        (dict(M=float("nan")), "M"),
        (dict(g=float("inf")), "g"),
        (dict(force_per_input=0.0), "force_per_input"),
        (dict(force_per_velocity=0.5), "force_per_velocity"),
        (dict(M="heavy"), "M"),
    ],
)
def test_bad_cartpole_parameters_name_the_field(kwargs, field):
    base = dict(M=1.0, m=0.1, l=0.5)
    base.update(kwargs)
    with pytest.raises(ValueError, match=rf"CartPole\.{field}\b"):
        CartPole(**base).check()


@pytest.mark.parametrize(
    "field, value", [("J_p", 0.0), ("J_r", -1.0), ("viscous", -0.1), ("coulomb", -1e-3), ("m", float("nan"))]
)
def test_bad_reaction_wheel_parameters_name_the_field(field, value):
    with pytest.raises(ValueError, match=rf"ReactionWheel\.{field}\b"):
        reaction_wheel_004().replace(**{field: value}).check()


def test_unknown_preset_lists_the_known_ones():
    with pytest.raises(ValueError, match="000"):
        pj.preset("001")
    assert isinstance(pj.preset("003"), CartPole)
