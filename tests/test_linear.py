import control
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.signal import cont2discrete

import pendjax as pj
from pendjax.linear import from_statespace, to_statespace


def _random_system(rng, n, m, p=1):
    return rng.normal(size=(n, n)), rng.normal(size=(n, m)), rng.normal(size=(p, n))


@pytest.mark.parametrize("seed", range(5))
def test_ctrb_and_obsv_equal_python_control(seed):
    rng = np.random.default_rng(seed)
    n, m, p = 2 + seed, 1 + seed % 2, 1 + (seed + 1) % 2
    A, B, C = _random_system(rng, n, m, p)
    np.testing.assert_allclose(pj.ctrb(A, B), control.ctrb(A, B), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(pj.obsv(A, C), control.obsv(A, C), rtol=1e-12, atol=1e-12)


def test_rank_and_condition_number():
    A, B = pj.linearize(pj.plants.cartpole_000())
    rep = pj.controllability(A, B)
    Wc = np.asarray(rep.matrix)
    assert int(rep.rank) == np.linalg.matrix_rank(Wc) == 4
    assert float(rep.cond) == pytest.approx(np.linalg.cond(Wc), rel=1e-10)
    # Measuring only the cart velocity loses the positions: not observable.
    rep = pj.observability(A, np.array([[0.0, 0.0, 1.0, 0.0]]))
    assert int(rep.rank) == np.linalg.matrix_rank(np.asarray(rep.matrix)) < 4
    # The 004 document's outputs (θ_p, θ_r) observe everything.
    A, B = pj.linearize(pj.plants.reaction_wheel_004())
    C = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0]])
    assert int(pj.observability(A, C).rank) == 4


@pytest.mark.parametrize("seed", range(3))
def test_c2d_equals_scipy_and_python_control(seed):
    rng = np.random.default_rng(10 + seed)
    A, B, C = _random_system(rng, 3 + seed, 1 + seed % 2)
    dt = 0.05
    Ad, Bd = pj.c2d(A, B, dt)
    Ad_ref, Bd_ref, *_ = cont2discrete((A, B, C, np.zeros((1, B.shape[1]))), dt, method="zoh")
    np.testing.assert_allclose(Ad, Ad_ref, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(Bd, Bd_ref, rtol=1e-10, atol=1e-12)
    sysd = control.c2d(control.ss(A, B, C, 0), dt, "zoh")
    np.testing.assert_allclose(Bd, sysd.B, rtol=1e-10, atol=1e-12)


def test_c2d_is_differentiable_in_dt():
    A, B = pj.linearize(pj.plants.cartpole_002())
    f = lambda dt: jnp.sum(pj.c2d(A, B, dt).B)
    h = 1e-6
    fd = (f(0.01 + h) - f(0.01 - h)) / (2 * h)
    assert float(jax.grad(f)(0.01)) == pytest.approx(float(fd), rel=1e-7)


def test_statespace_round_trip():
    A, B = pj.linearize(pj.plants.cartpole_003())
    sys = to_statespace(A, B)
    assert isinstance(sys, control.StateSpace)
    A2, B2, C2, D2 = from_statespace(sys)
    np.testing.assert_array_equal(A2, A)
    np.testing.assert_array_equal(B2, B)
    np.testing.assert_array_equal(C2, np.eye(4))
    np.testing.assert_array_equal(D2, np.zeros((4, 1)))
    assert to_statespace(A, B, dt=0.01).dt == 0.01


def test_linearize_is_differentiable_in_plant_parameters():
    plant = pj.plants.cartpole_000()
    # d A[θ̈, θ] / d m for the uniform rod, against central differences.
    f = lambda m: pj.linearize(plant.replace(m=m)).A[3, 1]
    h = 1e-7
    fd = (f(plant.m + h) - f(plant.m - h)) / (2 * h)
    assert float(jax.grad(f)(plant.m)) == pytest.approx(float(fd), rel=1e-6)


def test_linearize_rejects_a_wrong_operating_point():
    with pytest.raises(ValueError, match="x_eq"):
        pj.linearize(pj.plants.cartpole_000(), x_eq=jnp.zeros(3))


def test_matrix_shape_errors_name_the_argument():
    with pytest.raises(ValueError, match="A must be square"):
        pj.ctrb(np.zeros((2, 3)), np.zeros((2, 1)))
    with pytest.raises(ValueError, match="B must have shape"):
        pj.ctrb(np.zeros((3, 3)), np.zeros((2, 1)))
