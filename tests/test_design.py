
import control
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

import pendjax as pj
from pendjax.design import (
    PoleParametrization, acker, block_observer_gain, care, care_newton, dare, dlqr, dlqr_diagnostics, lqe, lqr,
    lqr_diagnostics, observer_gain, observer_gain_dyadic, place, place_dyadic, poly_from_roots,
)
from pendjax.plants import FRAME_004, cartpole_000, reaction_wheel_004

SWEEP_000 = (-1.0, -5.0, -10.0, -12.0, -15.0, -18.0, -20.0)
POLES_004 = np.array([-3.9 + 8.65j, -3.9 - 8.65j, -3.9, 0.0])


def _rel(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return np.max(np.abs(a - b)) / np.max(np.abs(b))


def _charpoly_matches(A, B, K, poles, rtol=1e-8):
    """Coefficients of det(sI - (A - BK)) against ∏(s - p): well conditioned even for clustered poles."""
    got = np.poly(np.asarray(A) - np.asarray(B) @ np.asarray(K))
    want = np.real(np.poly(np.asarray(poles)))
    scale = np.maximum(1.0, np.abs(want))
    return np.max(np.abs(got - want) / scale) < rtol


def _random_controllable(rng, n, m=1):
    while True:
        A, B = rng.normal(size=(n, n)), rng.normal(size=(n, m))
        if np.linalg.cond(control.ctrb(A, B)) < 1e8:
            return A, B


# ---------------------------------------------------------------- pole placement


@pytest.mark.parametrize("s", SWEEP_000)
def test_place_on_the_000_sweep_equals_acker_and_puts_the_poles_there(s):
    A, B = (np.asarray(M) for M in pj.linearize(cartpole_000()))
    spread = [s, s - 0.002, s - 0.004, s - 0.006]  # the document's poles
    K = place(A, B, spread)
    assert _rel(K, control.acker(A, B, spread)) < 1e-8
    assert _charpoly_matches(A, B, K, spread)
    # Exactly repeated poles, which control.place refuses, need no spreading here.
    with pytest.raises(ValueError):
        control.place(A, B, [s] * 4)
    K4 = place(A, B, [s] * 4)
    assert _charpoly_matches(A, B, K4, [s] * 4)
    assert _rel(K4, control.acker(A, B, [s] * 4)) < 1e-8


def test_place_equals_control_place_where_it_accepts_the_poles():
    A, B = (np.asarray(M) for M in pj.linearize(cartpole_000()))
    for poles in ([-2.0, -4.0, -6.0, -8.0], [-3 + 2j, -3 - 2j, -5.0, -7.0], [-10.0, -12.0, -15.0, -20.0]):
        assert _rel(place(A, B, poles), control.place(A, B, poles)) < 1e-8


def test_place_on_the_004_document_poles():
    """004's K = (-218.84, -19.22, 0, -0.0308), in its state order.

    With the text's a = 8.3² = 68.89 the gain is within 0.6 % (K4 1.5 %: it is
    printed to three digits and depends on a); the printed gain is exactly
    what a = 69.94 (ω = 8.363 rad/s, which the text rounds to 8.3) gives, and
    the same a reproduces the document's down controller (-58.06, -7.68, 0, 0.0308).
    """
    K_doc = np.array([-218.8401, -19.2190, 0.0, -0.0308])
    for a, tol in ((8.3**2, (0.006, 0.006, 0.016)), (69.938, (1e-4, 1e-4, 2e-3))):
        plant = reaction_wheel_004(a=a, viscous=0.0, coulomb=0.0)
        A, B = pj.linearize(plant)
        K_doc_frame = FRAME_004.gain_to_doc(place(A, B, POLES_004))[0]
        for i, t in zip((0, 1, 3), tol):
            assert abs(K_doc_frame[i] - K_doc[i]) <= t * abs(K_doc[i]), (a, i, K_doc_frame)
        assert abs(K_doc_frame[2]) < 1e-9
        assert _rel(place(A, B, POLES_004), control.acker(np.asarray(A), np.asarray(B), POLES_004)) < 1e-8
    # The down controller: linearised about hanging (θ_p = π), same poles.
    A, B = pj.linearize(reaction_wheel_004(a=69.938, viscous=0.0, coulomb=0.0),
                        x_eq=jnp.array([jnp.pi, 0.0, 0.0, 0.0]))
    K_down = FRAME_004.gain_to_doc(place(A, B, POLES_004))[0]
    np.testing.assert_allclose(K_down[[0, 1, 3]], [-58.0622, -7.6776, 0.0308], rtol=2e-4)


def test_place_on_200_random_controllable_systems():
    rng = np.random.default_rng(42)
    for trial in range(200):
        n = 2 + trial % 5
        A, B = _random_controllable(rng, n)
        n_pairs = rng.integers(0, n // 2 + 1)
        pairs = [complex(-rng.uniform(0.5, 5), rng.uniform(0.5, 5)) for _ in range(n_pairs)]
        poles = [p for c in pairs for p in (c, c.conjugate())] + list(-rng.uniform(0.5, 8, n - 2 * n_pairs))
        K = place(A, B, np.array(poles))
        assert _rel(K, control.acker(A, B, poles)) < 1e-8, trial
        assert _charpoly_matches(A, B, K, poles, rtol=1e-7), trial


def test_place_with_repeated_poles_on_random_systems():
    rng = np.random.default_rng(7)
    for n in range(2, 7):
        A, B = _random_controllable(rng, n)
        poles = [-2.0] * n
        K = place(A, B, poles)
        assert _rel(K, control.acker(A, B, poles)) < 1e-8
        assert _charpoly_matches(A, B, K, poles)


def test_poly_from_roots_matches_numpy():
    roots = np.array([-1.0, -2.0 + 3j, -2.0 - 3j, -0.5])
    np.testing.assert_allclose(poly_from_roots(roots), np.real(np.poly(roots)), rtol=1e-14)


def test_place_gradients_with_respect_to_poles_pass_check_grads():
    A, B = (np.asarray(M) for M in pj.linearize(cartpole_000()))
    # Repeated poles included: the gradient there is exact.
    for poles in (jnp.array([-10.0, -10.0, -10.0, -10.0]), jnp.array([-3.0, -5.0, -8.0, -9.0])):
        check_grads(lambda p: acker(A, B, p), (poles,), order=1, modes=["fwd", "rev"], rtol=1e-6)
    check_grads(lambda A_, B_: acker(A_, B_, jnp.array([-2.0, -3.0, -4.0, -5.0])), (A, B), order=1,
                modes=["fwd", "rev"], rtol=1e-5)


def test_place_vmaps_over_pole_sets():
    A, B = (np.asarray(M) for M in pj.linearize(cartpole_000()))
    sets = jnp.array([[s] * 4 for s in SWEEP_000])
    batched = jax.vmap(lambda p: acker(A, B, p))(sets)
    for i, s in enumerate(SWEEP_000):
        np.testing.assert_allclose(batched[i], place(A, B, [s] * 4), rtol=1e-12)


def test_place_errors():
    A, B = (np.asarray(M) for M in pj.linearize(cartpole_000()))
    with pytest.raises(ValueError, match="4 entries"):
        place(A, B, [-1.0, -2.0, -3.0])
    with pytest.raises(ValueError, match="no conjugate"):
        place(A, B, [-1 + 1j, -1 + 1j, -2.0, -3.0])
    with pytest.raises(ValueError, match="single-input"):
        place(A, np.hstack([B, B]), [-1.0, -2.0, -3.0, -4.0])
    with pytest.raises(ValueError, match="not controllable"):
        place(np.diag([1.0, 2.0]), np.array([[1.0], [0.0]]), [-1.0, -2.0])
    with pytest.raises(ValueError, match="A must be square"):
        place(np.zeros((2, 3)), B, [-1.0, -2.0])


def test_place_warns_on_an_ill_conditioned_controllability_matrix():
    A = np.diag([1.0, 1.0 + 1e-12, -2.0])  # cond(ctrb) ≈ 5e12, still full rank
    B = np.ones((3, 1))
    with pytest.warns(RuntimeWarning, match="ill-conditioned"):
        place(A, B, [-1.0, -2.0, -3.0])


def test_pole_parametrization_round_trip_and_stability():
    pp = PoleParametrization(n_real=2, n_pairs=1, margin=0.1)
    poles = np.array([-1.0, -2.0, -3.0 + 4.0j, -3.0 - 4.0j])
    theta = pp.from_poles(poles)
    np.testing.assert_allclose(np.sort_complex(np.asarray(pp.to_poles(theta))), np.sort_complex(poles), rtol=1e-12)
    rng = np.random.default_rng(0)
    for _ in range(100):
        p = np.asarray(pp.to_poles(jnp.asarray(rng.normal(scale=10, size=4))))
        assert np.all(p.real < -0.1)
        np.testing.assert_allclose(np.sort_complex(p), np.sort_complex(np.conj(p)))  # conjugate symmetry
    with pytest.raises(ValueError, match="real part"):
        pp.from_poles([0.5, -2.0, -3 + 1j, -3 - 1j])
    with pytest.raises(ValueError, match="conjugate pairs"):
        pp.from_poles([-1.0, -2.0, -3.0, -4.0])


def test_pole_parametrization_gives_smooth_gains():
    A, B = (np.asarray(M) for M in pj.linearize(cartpole_000()))
    pp = PoleParametrization(n_real=2, n_pairs=1)
    theta = pp.from_poles(np.array([-10.0, -10.0, -10.0 + 0.5j, -10.0 - 0.5j]))
    check_grads(lambda t: acker(A, B, pp.to_poles(t)), (theta,), order=1, modes=["fwd", "rev"], rtol=1e-6)


# ---------------------------------------------------------------- Riccati / LQR

TEXTBOOK = {
    # Double integrator: K = [1, √3], P = [[√3, 1], [1, √3]].
    "double_integrator": (np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]]), np.eye(2), np.eye(1)),
    # Laub (1979) example 2 / CAREX 1.2-style: unstable, coupled.
    "laub_2": (np.array([[4.0, 3.0], [-4.5, -3.5]]), np.array([[1.0], [-1.0]]),
               np.array([[9.0, 6.0], [6.0, 4.0]]), np.array([[1.0]])),
    # Two inputs, first-order lags.
    "two_inputs": (np.array([[-1.0, 1.0, 0.0], [0.0, -2.0, 1.0], [0.0, 0.0, 0.5]]), np.array([[1.0, 0.0], [0.0, 0.0], [0.0, 1.0]]),
                   np.diag([1.0, 2.0, 3.0]), np.array([[1.0, 0.2], [0.2, 2.0]])),
    # Singular Q (only the position weighted), as python-control's tests use.
    "singular_Q": (np.array([[0.0, 1.0], [-2.0, -0.1]]), np.array([[0.0], [1.0]]), np.diag([1.0, 0.0]), np.array([[0.1]])),
}


@pytest.mark.parametrize("name", sorted(TEXTBOOK))
def test_lqr_equals_python_control_on_textbook_cases(name):
    A, B, Q, R = TEXTBOOK[name]
    K, P, E = lqr(A, B, Q, R)
    Kc, Pc, Ec = control.lqr(A, B, Q, R)
    assert _rel(K, Kc) < 1e-8 and _rel(P, Pc) < 1e-8
    np.testing.assert_allclose(np.sort_complex(np.asarray(E)), np.sort_complex(Ec), rtol=1e-8)
    if name == "double_integrator":
        np.testing.assert_allclose(K, [[1.0, np.sqrt(3.0)]], rtol=1e-14)


def _random_lqr_problem(rng, n, m):
    A, B = rng.normal(size=(n, n)), rng.normal(size=(n, m))
    M, N = rng.normal(size=(n, n)), rng.normal(size=(m, m))
    return A, B, M @ M.T / n + 0.1 * np.eye(n), N @ N.T / m + 0.1 * np.eye(m)


def test_lqr_equals_python_control_on_200_random_systems():
    rng = np.random.default_rng(3)
    for trial in range(200):
        A, B, Q, R = _random_lqr_problem(rng, 2 + trial % 5, 1 + trial % 3)
        K, P, E = lqr(A, B, Q, R)
        Kc, Pc, _ = control.lqr(A, B, Q, R)
        assert _rel(P, Pc) < 1e-8 and _rel(K, Kc) < 1e-8, trial


def test_lqr_is_at_least_as_accurate_as_python_control_when_ill_conditioned():
    """Nearly singular Q makes P ill conditioned (cond up to 1e7); there the two differ by more
    than 1e-8, and the residual shows which one is off."""
    from pendjax.design import care_residual

    rng = np.random.default_rng(0)
    for _ in range(100):
        n, m = rng.integers(2, 7), rng.integers(1, 3)
        A, B = rng.normal(size=(n, n)), rng.normal(size=(n, m))
        M, N = rng.normal(size=(n, n)), rng.normal(size=(m, m))
        Q, R = M @ M.T + 1e-3 * np.eye(n), N @ N.T + 0.1 * np.eye(m)
        P = lqr(A, B, Q, R).P
        Pc = control.lqr(A, B, Q, R)[1]
        ours, theirs = float(care_residual(A, B, Q, R, P)), float(care_residual(A, B, Q, R, Pc))
        assert ours < 1e-12 and ours <= max(theirs, 1e-14) * 10


def test_dlqr_equals_python_control():
    rng = np.random.default_rng(5)
    for trial in range(100):
        A, B, Q, R = _random_lqr_problem(rng, 2 + trial % 5, 1 + trial % 2)
        A = 1.3 * A / max(np.abs(np.linalg.eigvals(A)))  # unstable, as a discretised pendulum is
        K, P, E = dlqr(A, B, Q, R)
        Kc, Pc, Ec = control.dlqr(A, B, Q, R)
        assert _rel(P, Pc) < 1e-8 and _rel(K, Kc) < 1e-8, trial
        np.testing.assert_allclose(np.sort_complex(np.asarray(E)), np.sort_complex(Ec), rtol=1e-7, atol=1e-10)


def test_dlqr_of_a_discretised_plant():
    A, B = pj.linearize(cartpole_000())
    Ad, Bd = pj.c2d(A, B, 0.01)
    K, P, E = dlqr(Ad, Bd, np.eye(4), np.eye(1))
    Kc, Pc, _ = control.dlqr(np.asarray(Ad), np.asarray(Bd), np.eye(4), np.eye(1))
    assert _rel(K, Kc) < 1e-8 and np.max(np.abs(np.asarray(E))) < 1


def test_lqe_equals_python_control():
    A, B = (np.asarray(M) for M in pj.linearize(reaction_wheel_004(viscous=0.0, coulomb=0.0)))
    C = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0]])
    G, QN, RN = np.eye(4), np.diag([1e-4, 1e-4, 1e-2, 1e-2]), np.diag([1e-6, 1e-5])
    L, P, E = lqe(A, G, C, QN, RN)
    Lc, Pc, Ec = control.lqe(A, G, C, QN, RN)
    assert _rel(L, Lc) < 1e-8 and _rel(P, Pc) < 1e-8
    assert L.shape == (4, 2)


def test_riccati_gradients_pass_check_grads():
    rng = np.random.default_rng(11)
    A, B, Q, R = _random_lqr_problem(rng, 4, 2)
    # Under jit the Python-boundary checks step aside: the finite-difference probes of
    # check_grads make Q and R slightly non-symmetric, and only their symmetric parts count.
    K_of = jax.jit(lambda A_, B_, Q_, R_: lqr(A_, B_, Q_, R_).K)
    P_of = jax.jit(care)
    for f in (K_of, P_of):
        check_grads(f, (A, B, Q, R), order=1, modes=["fwd", "rev"], rtol=1e-5, atol=1e-7)
    Ad = 1.2 * A / max(np.abs(np.linalg.eigvals(A)))
    check_grads(jax.jit(lambda *a: dlqr(*a).K), (Ad, B, Q, R), order=1, modes=["fwd", "rev"], rtol=1e-5, atol=1e-7)


def test_implicit_gradient_equals_the_unrolled_newton_gradient():
    rng = np.random.default_rng(12)
    A, B, Q, R = _random_lqr_problem(rng, 4, 1)
    K0 = lqr(A, B, 4 * Q, R).K  # a stabilising start, not the optimum
    cost = lambda P: jnp.sum(P**2)
    for argnum in range(4):
        g_implicit = jax.grad(lambda *a: cost(care(*a)), argnums=argnum)(A, B, Q, R)
        g_unrolled = jax.grad(lambda *a: cost(care_newton(*a, K0, iterations=25)), argnums=argnum)(A, B, Q, R)
        assert _rel(g_implicit, g_unrolled) < 1e-8, argnum


def test_lqr_vmaps_over_10000_weight_sets_and_equals_the_loop():
    A, B = (np.asarray(M) for M in pj.linearize(cartpole_000()))
    rng = np.random.default_rng(1)
    log_q = rng.uniform(-2, 2, size=(10_000, 4))
    log_r = rng.uniform(-2, 2, size=(10_000,))
    Qs = jax.vmap(jnp.diag)(jnp.exp(log_q))
    Rs = jnp.exp(log_r)[:, None, None]
    Ks = jax.jit(jax.vmap(lambda Q, R: lqr(A, B, Q, R).K))(Qs, Rs)
    assert Ks.shape == (10_000, 1, 4) and np.all(np.isfinite(Ks))
    for i in rng.choice(10_000, size=20, replace=False):
        assert _rel(Ks[i], control.lqr(A, B, np.asarray(Qs[i]), np.asarray(Rs[i]))[0]) < 1e-8


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(R=np.array([[-1.0]])), "R must be positive definite"),
        (dict(R=np.array([[1.0, 2.0], [0.0, 1.0]]), B=np.zeros((2, 2)) + np.eye(2)), "R must be symmetric"),
        (dict(Q=np.array([[1.0, 0.0], [0.0, -1.0]])), "Q must be positive semidefinite"),
        (dict(Q=np.array([[1.0, 1.0], [0.0, 1.0]])), "Q must be symmetric"),
        (dict(A=np.array([[np.nan, 1.0], [0.0, 0.0]])), "A must be finite"),
        (dict(B=np.zeros((3, 1))), r"B must have shape \(2, "),
        (dict(Q=np.eye(3)), r"Q must have shape \(2, 2\)"),
        (dict(A=np.diag([1.0, -1.0]), B=np.array([[0.0], [1.0]])), "not stabilizable"),
    ],
)
def test_lqr_bad_inputs(kwargs, match):
    args = dict(A=np.array([[0.0, 1.0], [0.0, 0.0]]), B=np.array([[0.0], [1.0]]), Q=np.eye(2), R=np.eye(1))
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        lqr(**args)


def test_diagnostics_flag_a_non_stabilisable_case_under_jit():
    A, B = np.diag([1.0, -1.0]), np.array([[0.0], [1.0]])  # the unstable mode is unreachable
    Q, R = np.eye(2), np.eye(1)

    @jax.jit
    def solve(A):
        P = care(A, B, Q, R)
        return P, lqr_diagnostics(A, B, Q, R, P)

    _, diag = solve(A)
    assert not bool(diag.ok)
    _, diag = solve(np.array([[0.0, 1.0], [0.0, 0.0]]))
    assert bool(diag.ok) and float(diag.residual) < 1e-12
    Pd = jax.jit(dare)(np.diag([1.5, 0.5]), B, Q, R)
    assert not bool(dlqr_diagnostics(np.diag([1.5, 0.5]), B, Q, R, Pd).ok)


# ---------------------------------------------------------------- observers

C_004 = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])  # y = (θ_p, θ_r)
OBS_POLES_004 = np.array([-39 + 8.65j, -39 - 8.65j, -39.0, -40.0])


def test_single_output_observer_places_the_error_poles():
    A, _ = (np.asarray(M) for M in pj.linearize(cartpole_000()))
    C = np.array([[1.0, 1.0, 0.0, 0.0]])
    poles = [-20.0, -21.0, -22.0, -23.0]
    L = observer_gain(A, C, poles)
    np.testing.assert_allclose(L, control.acker(A.T, C.T, poles)[None, :].T, rtol=1e-8)
    np.testing.assert_allclose(np.sort(np.linalg.eigvals(A - np.asarray(L) @ C).real), np.sort(poles), rtol=1e-6)


def test_004_full_observer_from_two_outputs():
    A, _ = (np.asarray(M) for M in pj.linearize(reaction_wheel_004(viscous=0.0, coulomb=0.0)))
    L = observer_gain_dyadic(A, C_004, OBS_POLES_004)
    assert L.shape == (4, 2)
    assert _charpoly_matches(A.T, C_004.T, np.asarray(L).T, OBS_POLES_004)
    # python-control's (MATLAB's) robust place: another gain, the same error poles.
    Lc = control.place(A.T, C_004.T, OBS_POLES_004).T
    assert _charpoly_matches(A.T, C_004.T, Lc.T, OBS_POLES_004)


def test_004_decoupled_observers():
    """Pendulum (θ_p, θ̇_p) from θ_p and wheel (θ_r, θ̇_r) from θ_r: a block gain, the union of poles."""
    A, _ = (np.asarray(M) for M in pj.linearize(reaction_wheel_004(viscous=0.0, coulomb=0.0)))
    L = block_observer_gain(A, C_004, blocks=[(0, 2), (1, 3)],
                            poles_per_block=[OBS_POLES_004[:2], OBS_POLES_004[2:]])
    assert float(L[1, 0]) == 0.0 and float(L[0, 1]) == 0.0
    assert _charpoly_matches(A.T, C_004.T, np.asarray(L).T, OBS_POLES_004)
    with pytest.raises(ValueError, match="block diagonal"):
        block_observer_gain(A + np.eye(4)[::-1], C_004, [(0, 2), (1, 3)], [OBS_POLES_004[:2], OBS_POLES_004[2:]])


def test_place_dyadic_on_a_two_input_system():
    rng = np.random.default_rng(2)
    A, B = rng.normal(size=(4, 4)), rng.normal(size=(4, 2))
    poles = [-1.0, -2.0, -3.0, -3.0]
    K = place_dyadic(A, B, poles)
    assert K.shape == (2, 4)
    assert _charpoly_matches(A, B, K, poles)
