"""The rotary (Furuta) pendulum, the QUBE-Servo 2 preset, against an independent derivation.

The oracle is written here from the 3-D geometry alone: the arm's rotation
``Rz(θ)``, the pendulum's orientation ``R(θ, α) = Rz(θ) Rx(-α)`` (its rod
along the body z axis, swinging about the arm), its centre of mass, and its
body angular velocity from ``Rᵀ Ṙ``. JAX differentiates the Lagrangian
(Euler–Lagrange: ``M(q) q̈ = ∂L/∂q - (∂²L/∂q̇∂q) q̇ + Q``), so nothing of the
plant's closed form is shared.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import pendjax as pj
from pendjax.plants import ALPHA, ALPHA_DOT, ARM, ARM_DOT, FurutaPendulum, qube_servo2
from user_plants import GymCartPole, UserQube

jax.config.update("jax_enable_x64", True)

PLANT = qube_servo2()


def _rz(t):
    c, s = jnp.cos(t), jnp.sin(t)
    return jnp.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rx(t):
    c, s = jnp.cos(t), jnp.sin(t)
    return jnp.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _lagrangian(p):
    """``L(q, q̇)`` and the pendulum's centre of mass, from the rig's geometry (uniform rods)."""
    Jr = p.mr * p.Lr**2 / 3  # the arm, a rod about one end, turning about z
    I_body = jnp.diag(jnp.array([1.0, 1.0, 0.0])) * (p.mp * p.Lp**2 / 12)  # the rod along its body z axis

    def orientation(q):
        # The pivot axis is the arm (body x); α > 0 leans the top towards +θ travel.
        return _rz(q[0]) @ _rx(-q[1])

    def com(q):
        arm_tip = _rz(q[0]) @ jnp.array([p.Lr, 0.0, 0.0])
        return arm_tip + orientation(q) @ jnp.array([0.0, 0.0, p.Lp / 2])

    def L(q, qd):
        v = jax.jvp(com, (q,), (qd,))[1]
        R, R_dot = jax.jvp(orientation, (q,), (qd,))
        W = R.T @ R_dot  # skew matrix of the body angular velocity
        omega = jnp.array([W[2, 1], W[0, 2], W[1, 0]])
        T = 0.5 * Jr * qd[0] ** 2 + 0.5 * p.mp * v @ v + 0.5 * omega @ I_body @ omega
        V = p.mp * p.g * com(q)[2]
        return T - V

    return L, com


def _oracle_dynamics(p, s, u, d=0.0):
    L, _ = _lagrangian(p)
    q, qd = s[:2], s[2:]
    fwd = jax.jacfwd  # forward mode throughout: two coordinates, and a smaller program to compile
    M = fwd(fwd(L, argnums=1), argnums=1)(q, qd)
    dL_dq = fwd(L, argnums=0)(q, qd)
    mixed = fwd(fwd(L, argnums=1), argnums=0)(q, qd)
    tau = p.kt * (u - p.km * qd[0]) / p.Rm
    Q = jnp.array([tau - p.Dr * qd[0], -p.Dp * qd[1] + d])
    qdd = jnp.linalg.solve(M, dL_dq - mixed @ qd + Q)
    return jnp.concatenate([qd, qdd])


def _oracle_energy(p, s):
    L, com = _lagrangian(p)
    q, qd = s[:2], s[2:]
    T = L(q, qd) - L(q, jnp.zeros(2))  # L = T - V with T quadratic in q̇
    return T + p.mp * p.g * (com(q)[2] - com(jnp.zeros(2))[2])


def _random_states(n, seed):
    rng = np.random.default_rng(seed)
    return [
        (
            jnp.asarray(rng.uniform(-1, 1, 4) * np.array([4.0, 4.0, 20.0, 30.0])),
            float(rng.uniform(-10, 10)),
            float(rng.uniform(-0.01, 0.01)),
        )
        for _ in range(n)
    ]


def test_dynamics_and_energy_equal_the_lagrangian_derivation():
    oracle_f = jax.jit(lambda s, u, d: _oracle_dynamics(PLANT, s, u, d))
    oracle_E = jax.jit(lambda s: _oracle_energy(PLANT, s))
    for s, u, d in _random_states(20, 0):
        ours, oracle = PLANT.dynamics(s, jnp.array([u]), d), oracle_f(s, u, d)
        np.testing.assert_allclose(ours, oracle, rtol=1e-10, atol=1e-10 * float(jnp.max(jnp.abs(oracle))))
        assert float(PLANT.energy(s)) == pytest.approx(float(oracle_E(s)), rel=1e-10, abs=1e-14)


def test_the_signs_follow_the_documented_convention():
    """A positive voltage turns the arm to +θ and tips the pendulum back (α̈ < 0); the top of a pendulum at α > 0
    leans towards the arm tip's direction of travel, and gravity makes α grow."""
    f = PLANT.dynamics(jnp.zeros(4), jnp.array([1.0]))
    assert float(f[ARM_DOT]) > 0 and float(f[ALPHA_DOT]) < 0
    f = PLANT.dynamics(jnp.zeros(4).at[ALPHA].set(0.1), jnp.zeros(1))
    assert float(f[ALPHA_DOT]) > 0
    _, com = _lagrangian(PLANT)
    lean = com(jnp.array([0.0, 0.3])) - com(jnp.zeros(2))
    assert float(lean[1]) > 0  # at θ = 0 the arm tip travels along +y as θ grows


def test_energy_is_conserved_without_losses_and_its_reference_points():
    lossless = PLANT.replace(Dr=0.0, Dp=0.0, km=0.0)
    free = pj.StateFeedback(K=jnp.zeros((1, 4)))
    x0 = jnp.array([0.0, 2.5, 3.0, -4.0])  # large swings, the arm whirling
    traj = pj.simulate(lossless, free, x0, duration=3.0, dt=2.5e-4, save_every=40)
    E = np.asarray(jax.vmap(lossless.energy)(traj.xs))
    scale = float(PLANT.mp * PLANT.g * PLANT.pendulum_com)
    assert np.max(np.abs(E - E[0])) < 1e-10 * (np.max(np.abs(E)) + scale)
    # With the rig's damping and back-EMF it only falls.
    traj = pj.simulate(PLANT, free, x0, duration=3.0, dt=2.5e-4, save_every=40)
    E = np.asarray(jax.vmap(PLANT.energy)(traj.xs))
    assert np.all(np.diff(E) <= 1e-12) and E[-1] < E[0] - 0.1 * scale
    # Zero upright at rest, -2 mp g lp hanging; both are equilibria.
    assert float(PLANT.energy(PLANT.upright())) == 0.0
    assert float(PLANT.energy(PLANT.hanging())) == pytest.approx(-2 * scale, rel=1e-12)
    for name, x in PLANT.equilibria().items():
        np.testing.assert_allclose(PLANT.dynamics(x, jnp.zeros(1)), 0.0, atol=1e-12, err_msg=name)


def test_linearisation_equals_the_oracles_jacobian_and_the_closed_form():
    A, B = pj.linearize(PLANT)
    zero = jnp.zeros(4)
    A_ref, B_ref = jax.jit(jax.jacfwd(lambda s, u: _oracle_dynamics(PLANT, s, u), argnums=(0, 1)))(zero, 0.0)
    B_ref = B_ref[:, None]
    np.testing.assert_allclose(np.asarray(A), np.asarray(A_ref), rtol=1e-8, atol=1e-8 * float(jnp.abs(A_ref).max()))
    np.testing.assert_allclose(np.asarray(B), np.asarray(B_ref), rtol=1e-8, atol=1e-8 * float(jnp.abs(B_ref).max()))
    A_cf, B_cf = PLANT.linear_model()
    np.testing.assert_allclose(A_cf, np.asarray(A), rtol=1e-12, atol=1e-12 * np.abs(A_cf).max())
    np.testing.assert_allclose(B_cf, np.asarray(B), rtol=1e-12, atol=1e-12 * np.abs(B_cf).max())


def test_open_loop_poles_and_lqr_against_python_control():
    import control

    A, B = (np.asarray(M) for M in pj.linearize(PLANT))
    eig = np.linalg.eigvals(A)
    unstable = eig[eig.real > 1e-9]
    assert len(unstable) == 1 and abs(unstable[0].imag) < 1e-9
    assert 5.0 < unstable[0].real < 20.0  # 10.2 1/s for the published parameters
    assert np.sum(np.abs(eig) < 1e-9) == 1  # the arm angle: no restoring force
    rest = eig[(eig.real <= 1e-9) & (np.abs(eig) >= 1e-9)]
    assert len(rest) == 2 and np.all(rest.real < 0)
    Q, R = np.diag([5.0, 1.0, 0.1, 0.1]), np.array([[1.0]])
    K_ref, _, _ = control.lqr(A, B, Q, R)
    K = np.asarray(pj.design.lqr(A, B, Q, R).K)
    np.testing.assert_allclose(K, K_ref, rtol=1e-8, atol=1e-8 * np.abs(K_ref).max())
    assert np.all(np.linalg.eigvals(A - B @ K).real < 0)


@pytest.mark.parametrize(
    "field, value", [("mp", -0.024), ("mr", -1.0), ("Lp", 0.0), ("Rm", float("nan")), ("Dr", -1e-4)]
)
def test_check_names_the_bad_field(field, value):
    with pytest.raises(ValueError, match=rf"FurutaPendulum\.{field}\b"):
        PLANT.replace(**{field: value}).check()


def test_preset_and_protocol():
    plant = pj.preset("qube")
    assert isinstance(plant, FurutaPendulum) and pj.FurutaPendulum is FurutaPendulum and plant == PLANT
    info = pj.plants.describe(plant)
    assert (info.state_dim, info.input_dim, info.angle_indices, info.rate_indices) == (4, 1, (ALPHA,), (ALPHA_DOT,))
    assert info.elementwise and plant.input_label == "V [V]"
    assert (ARM, ALPHA, ARM_DOT, ALPHA_DOT) == (0, 1, 2, 3)
    # Derived quantities follow a perturbed field.
    assert float(plant.replace(Lp=0.2).pendulum_inertia) == pytest.approx(0.024 * 0.2**2 / 3)
    g = plant.sketch(np.array([0.5, 0.3, 0.0, 0.0]))
    np.testing.assert_allclose(g["points"][0], [0.085 * 0.5, 0.0])
    np.testing.assert_allclose(g["points"][1] - g["points"][0], [0.129 * np.sin(0.3), 0.129 * np.cos(0.3)])


def test_component_layout_equals_the_vector_one():
    xs = [s for s, _, _ in _random_states(6, 3)]
    X = jnp.stack(xs)
    u = jnp.linspace(-10.0, 10.0, 6)
    d = jnp.linspace(-0.01, 0.01, 6)
    comp = PLANT.dynamics(tuple(X.T), u[None, :], d)
    ref = jax.vmap(lambda x, v, e: PLANT.dynamics(x, jnp.array([v]), e))(X, u, d)
    np.testing.assert_allclose(np.asarray(comp).T, np.asarray(ref), rtol=1e-14, atol=1e-12)


def test_cart_pole_families_refuse_the_rotary_pendulum():
    """It has no ``pendulum_energy``, so the energy swing-up (a cart-pole law) does not take it."""
    from pendjax.tune.swing_up import SwingUpFamily

    assert not hasattr(PLANT, "pendulum_energy")
    with pytest.raises(ValueError, match="cart-pole"):
        SwingUpFamily(PLANT, pj.SoftplusClip(10.0))


def test_user_qube_equals_the_shipped_plant():
    user = UserQube().check()
    assert pj.plants.describe(user).angle_indices == (ALPHA,)
    for s, u, d in _random_states(20, 1):
        ours, theirs = PLANT.dynamics(s, jnp.array([u]), d), user.dynamics(s, jnp.array([u]), d)
        np.testing.assert_allclose(theirs, ours, rtol=1e-10, atol=1e-10 * float(jnp.max(jnp.abs(ours))))
    np.testing.assert_allclose(
        np.asarray(pj.linearize(user).A), np.asarray(pj.linearize(PLANT).A), rtol=1e-10, atol=1e-10
    )


def test_gym_cartpole_is_a_uniform_rod_cart_pole():
    """Gym's equations are pendjax's cart-pole with a uniform rod of half-length 0.5 m (J = m l²/3 about its centre)."""
    gym = GymCartPole().check()
    ref = pj.CartPole(M=1.0, m=0.1, l=0.5, J=0.1 * 0.5**2 / 3, g=9.8)
    rng = np.random.default_rng(2)
    for _ in range(10):
        s = jnp.asarray(rng.uniform(-1, 1, 4) * np.array([1.0, 3.0, 2.0, 5.0]))
        u, d = float(rng.uniform(-10, 10)), float(rng.uniform(-1, 1))
        np.testing.assert_allclose(
            gym.dynamics(s, jnp.array([u]), d), ref.dynamics(s, jnp.array([u]), d), rtol=1e-12, atol=1e-12
        )
    with pytest.raises(ValueError, match="masspole"):
        gym.replace(masspole=-0.1).check()
