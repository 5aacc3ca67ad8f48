"""The double inverted pendulum on a cart against an independent derivation.

The oracle is written here from the geometry alone: the positions of the
two centres of mass, the kinetic and potential energies and a Rayleigh
dissipation function. JAX differentiates that Lagrangian (Euler–Lagrange:
``M(q) q̈ = ∂L/∂q - (∂²L/∂q̇∂q) q̇ + Q``), so nothing of the plant's
closed-form mass matrix or adjugate solve is shared.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import pendjax as pj
from pendjax.plants import DoublePendulumCart, double_pendulum_cart


def _geometry(p):
    """Centre-of-mass distance and inertia of each link, from the link model's definition."""
    if p.links == "rods":
        return (p.l1 / 2, p.l2 / 2), (p.m1 * p.l1**2 / 12, p.m2 * p.l2**2 / 12)
    return (p.l1, p.l2), (0.0, 0.0)


def _lagrangian(p):
    (c1, c2), (J1, J2) = _geometry(p)

    def centres(q):
        x, t1, t2 = q
        joint = jnp.array([x + p.l1 * jnp.sin(t1), p.l1 * jnp.cos(t1)])
        com1 = jnp.array([x + c1 * jnp.sin(t1), c1 * jnp.cos(t1)])
        com2 = joint + jnp.array([c2 * jnp.sin(t2), c2 * jnp.cos(t2)])
        return com1, com2

    def L(q, qd):
        J = jax.jacfwd(centres)(q)
        v1, v2 = J[0] @ qd, J[1] @ qd
        T = (
            0.5 * p.M * qd[0] ** 2
            + 0.5 * p.m1 * v1 @ v1
            + 0.5 * p.m2 * v2 @ v2
            + 0.5 * J1 * qd[1] ** 2
            + 0.5 * J2 * qd[2] ** 2
        )
        com1, com2 = centres(q)
        V = p.g * (p.m1 * com1[1] + p.m2 * com2[1])
        return T - V

    def R(qd):  # Rayleigh dissipation: cart, pivot, and the joint between the links (relative rate)
        return 0.5 * p.f_c * qd[0] ** 2 + 0.5 * p.f1 * qd[1] ** 2 + 0.5 * p.f2 * (qd[2] - qd[1]) ** 2

    return L, R, centres


def _oracle_dynamics(p, s, u):
    L, R, _ = _lagrangian(p)
    q, qd = s[:3], s[3:]
    M = jax.hessian(L, argnums=1)(q, qd)
    dL_dq = jax.grad(L, argnums=0)(q, qd)
    mixed = jax.jacfwd(jax.grad(L, argnums=1), argnums=0)(q, qd)
    Q = -jax.grad(R)(qd) + jnp.array([u, 0.0, 0.0])
    qdd = jnp.linalg.solve(M, dL_dq - mixed @ qd + Q)
    return jnp.concatenate([qd, qdd])


def _oracle_energy(p, s):
    L, _, centres = _lagrangian(p)
    q, qd = s[:3], s[3:]
    T = L(q, qd) - L(q, jnp.zeros(3))  # L = T - V with T quadratic in q̇
    com1, com2 = centres(q)
    com1_up, com2_up = centres(jnp.zeros(3))
    V = p.g * (p.m1 * (com1[1] - com1_up[1]) + p.m2 * (com2[1] - com2_up[1]))
    return T + V


PLANTS = {
    "rods": double_pendulum_cart(),
    "points, joint friction": double_pendulum_cart(links="points", f1=0.02, f2=0.05).replace(f_c=0.3),
}


@pytest.mark.parametrize("name", list(PLANTS))
def test_dynamics_and_energy_equal_the_lagrangian_derivation(name):
    plant = PLANTS[name]
    oracle_f = jax.jit(lambda s, u: _oracle_dynamics(plant, s, u))
    rng = np.random.default_rng(0)
    for _ in range(20):
        s = jnp.asarray(rng.uniform(-1, 1, 6) * np.array([0.5, 3.0, 3.0, 2.0, 5.0, 5.0]))
        u = float(rng.uniform(-10, 10))
        ours, oracle = plant.dynamics(s, jnp.array([u])), oracle_f(s, u)
        np.testing.assert_allclose(ours, oracle, rtol=1e-10, atol=1e-10 * float(jnp.max(jnp.abs(oracle))))
        assert float(plant.energy(s)) == pytest.approx(float(_oracle_energy(plant, s)), rel=1e-12, abs=1e-12)


@pytest.mark.parametrize("name", list(PLANTS))
def test_linearisation_equals_the_hand_derivation_to_1e_8(name):
    """Upright at rest: ``M0 q̈ = K q - D q̇ + e1 u`` with K the Hessian of -V and D that of the dissipation."""
    plant = PLANTS[name]
    L, R, _ = _lagrangian(plant)
    zero = jnp.zeros(3)
    M0 = jax.hessian(L, argnums=1)(zero, zero)
    K = jax.hessian(L, argnums=0)(zero, zero)
    D = jax.hessian(R)(zero)
    Minv = np.linalg.inv(np.asarray(M0))
    A_ref = np.block([[np.zeros((3, 3)), np.eye(3)], [Minv @ np.asarray(K), -Minv @ np.asarray(D)]])
    B_ref = np.concatenate([np.zeros(3), Minv[:, 0]])[:, None]
    A, B = pj.linearize(plant)
    np.testing.assert_allclose(np.asarray(A), A_ref, rtol=1e-8, atol=1e-8 * np.abs(A_ref).max())
    np.testing.assert_allclose(np.asarray(B), B_ref, rtol=1e-8, atol=1e-8 * np.abs(B_ref).max())
    assert np.linalg.matrix_rank(np.asarray(pj.ctrb(A, B))) == 6  # controllable from the cart force


def test_energy_is_conserved_without_friction_and_dissipated_with_it():
    free = pj.StateFeedback(K=jnp.zeros((1, 6)))
    x0 = jnp.array([0.0, 2.5, -2.0, 0.3, 1.0, -1.0])  # large, chaotic swings
    traj = pj.simulate(PLANTS["rods"], free, x0, duration=5.0, dt=2.5e-4, save_every=40)
    E = np.asarray(jax.vmap(PLANTS["rods"].energy)(traj.xs))
    assert np.max(np.abs(E - E[0])) < 1e-7 * (np.max(np.abs(E)) + 1.0)
    lossy = PLANTS["points, joint friction"]
    traj = pj.simulate(lossy, free, x0, duration=5.0, dt=2.5e-4, save_every=40)
    E = np.asarray(jax.vmap(lossy.energy)(traj.xs))
    assert np.all(np.diff(E) <= 1e-9) and E[-1] < E[0] - 0.1


def test_hanging_is_stable_and_upright_is_not():
    plant = PLANTS["rods"]
    A_up, _ = pj.linearize(plant)
    A_down, _ = pj.linearize(plant, plant.hanging())
    assert np.max(np.linalg.eigvals(np.asarray(A_up)).real) > 1.0
    assert np.max(np.linalg.eigvals(np.asarray(A_down)).real) < 1e-9
    np.testing.assert_allclose(np.asarray(plant.hanging())[[1, 2]], [np.pi, np.pi])


def test_component_layout_equals_vmap_and_the_plant_validates_itself():
    plant = PLANTS["rods"]
    K = pj.design.lqr(*pj.linearize(plant), jnp.eye(6), jnp.eye(1)).K
    ctrl = pj.StateFeedback(K=K, saturation=pj.Clip(40.0))
    x0 = jnp.zeros((5, 6)).at[:, 1].set(jnp.linspace(-0.1, 0.1, 5)).at[:, 2].set(0.05)
    a = pj.simulate_batch(plant, ctrl, x0, duration=1.0, layout="components")
    b = pj.simulate_batch(plant, ctrl, x0, duration=1.0, layout="vmap")
    np.testing.assert_allclose(a.xs, b.xs, rtol=1e-12, atol=1e-14)
    with pytest.raises(ValueError, match=r"DoublePendulumCart\.m2"):
        plant.replace(m2=-1.0).check()
    with pytest.raises(ValueError, match="links"):
        DoublePendulumCart(M=1.0, m1=0.1, m2=0.1, l1=0.3, l2=0.3, links="cones")
