import control
import jax
import jax.extend
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

import pendjax as pj
from pendjax.design import (
    PoleParametrization,
    acker,
    block_observer_gain,
    care,
    care_newton,
    dare,
    dlqr,
    dlqr_diagnostics,
    lqe,
    lqr,
    lqr_diagnostics,
    observer_gain,
    observer_gain_dyadic,
    place,
    place_dyadic,
    poly_from_roots,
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
    A, B = pj.linearize(reaction_wheel_004(a=69.938, viscous=0.0, coulomb=0.0), x_eq=jnp.array([jnp.pi, 0.0, 0.0, 0.0]))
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
    check_grads(
        lambda A_, B_: acker(A_, B_, jnp.array([-2.0, -3.0, -4.0, -5.0])),
        (A, B),
        order=1,
        modes=["fwd", "rev"],
        rtol=1e-5,
    )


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
    "laub_2": (
        np.array([[4.0, 3.0], [-4.5, -3.5]]),
        np.array([[1.0], [-1.0]]),
        np.array([[9.0, 6.0], [6.0, 4.0]]),
        np.array([[1.0]]),
    ),
    # Two inputs, first-order lags.
    "two_inputs": (
        np.array([[-1.0, 1.0, 0.0], [0.0, -2.0, 1.0], [0.0, 0.0, 0.5]]),
        np.array([[1.0, 0.0], [0.0, 0.0], [0.0, 1.0]]),
        np.diag([1.0, 2.0, 3.0]),
        np.array([[1.0, 0.2], [0.2, 2.0]]),
    ),
    # Singular Q (only the position weighted), as python-control's tests use.
    "singular_Q": (
        np.array([[0.0, 1.0], [-2.0, -0.1]]),
        np.array([[0.0], [1.0]]),
        np.diag([1.0, 0.0]),
        np.array([[0.1]]),
    ),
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
    every = (0, 1, 2, 3)
    g_implicit = jax.jit(jax.grad(lambda *a: cost(care(*a)), argnums=every))(A, B, Q, R)
    g_unrolled = jax.jit(jax.grad(lambda *a: cost(care_newton(*a, K0, iterations=25)), argnums=every))(A, B, Q, R)
    for argnum in every:
        assert _rel(g_implicit[argnum], g_unrolled[argnum]) < 1e-8, argnum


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
    L = block_observer_gain(A, C_004, blocks=[(0, 2), (1, 3)], poles_per_block=[OBS_POLES_004[:2], OBS_POLES_004[2:]])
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


# ---------------------------------------------------------------- precision, transformations, extreme problems

PRESET_NAMES = ("000", "002", "003", "004", "double_pendulum")


def _preset_model(name):
    from pendjax.plants import preset

    A, B = pj.linearize(preset(name))
    return np.asarray(A), np.asarray(B)


@pytest.mark.parametrize("name", PRESET_NAMES)
def test_float32_lqr_and_dlqr_on_every_preset_match_float64(name):
    """float32 in, float32 solve out, within 1e-4 of the float64 solve (the residual test scales with eps)."""
    A, B = _preset_model(name)
    n, m = B.shape
    Ad, Bd = (np.asarray(M) for M in pj.c2d(A, B, 0.01))
    for solve, (a, b) in ((lqr, (A, B)), (dlqr, (Ad, Bd))):
        f64 = solve(a, b, np.eye(n), np.eye(m))
        f32 = solve(*(np.asarray(M, np.float32) for M in (a, b, np.eye(n), np.eye(m))))
        assert f32.K.dtype == jnp.float32 and f32.P.dtype == jnp.float32
        assert _rel(f32.K, f64.K) < 1e-4 and _rel(f32.P, f64.P) < 1e-4, solve.__name__


def test_float32_without_x64_and_under_grad():
    """JAX's default precision: no ConcretizationTypeError under grad, value checks skipped on tracers
    (under jit too: tests/probes_synthesis.py)."""
    from pendjax.plants import cartpole_003

    plant = cartpole_003()
    with jax.enable_x64(False):
        A, B = pj.linearize(plant)
        assert A.dtype == jnp.float32
        res = lqr(A, B, jnp.eye(4), jnp.eye(1))
        assert res.K.dtype == jnp.float32
        g32 = jax.grad(lambda q: jnp.sum(lqr(A, B, jnp.diag(q), jnp.eye(1)).K))(jnp.ones(4))
    A, B = (np.asarray(M) for M in pj.linearize(plant))
    assert _rel(res.K, lqr(A, B, np.eye(4), np.eye(1)).K) < 1e-4

    # The float32 gradient against central differences through control.lqr (in float64).
    def k_sum(q):
        return np.sum(control.lqr(A, B, np.diag(q), np.eye(1))[0])

    h = 1e-6
    fd = np.array([(k_sum(np.ones(4) + h * e) - k_sum(np.ones(4) - h * e)) / (2 * h) for e in np.eye(4)])
    assert _rel(g32, fd) < 1e-3


def _scaled_python_control(A, B, Q, R):
    """control.lqr on the problem rescaled to unit diagonal of its own first P, then two Newton–Kleinman steps
    with scipy's Lyapunov solver: an oracle built from python-control and scipy alone."""
    from scipy.linalg import solve_continuous_lyapunov

    d = 2.0 ** np.round(-0.5 * np.log2(np.abs(np.diag(control.lqr(A, B, Q, R)[1]))))
    As, Bs, Qs = A * d[None, :] / d[:, None], B / d[:, None], Q * np.outer(d, d)
    P = control.lqr(As, Bs, Qs, R)[1]
    G = Bs @ np.linalg.solve(R, Bs.T)
    for _ in range(2):
        res = As.T @ P + P @ As - P @ G @ P + Qs
        P = P + solve_continuous_lyapunov((As - G @ P).T, -res)
        P = 0.5 * (P + P.T)
    return P / np.outer(d, d)


@pytest.mark.parametrize("name", PRESET_NAMES)
def test_extreme_weights_and_a_nearly_uncontrollable_mode_are_solved(name):
    """R = 1e-12, Q = 1e14 I and B[3] = 1e-6 on every preset, against python-control.

    Cheap control makes ``BᵀP`` cancel to many digits, so K from P (as
    control.lqr computes it) carries only some of them: control.lqr's K is
    off by up to 1e-4 on these (003, R = 1e-12), as are both its and our
    closed-loop eigenvalues (the slow ones move by ‖BK‖·eps), measured
    against 60-digit arithmetic while writing this. P is an oracle to 1e-6;
    K is checked by the Riccati equation written with K, and loosely against
    control.lqr. With B[3] = 1e-6 control.lqr's own P is off by up to 2 %
    (000; 4e-4 on 002, 1e-4 on 004): P has entries 1e19 beside 1. The same
    control.lqr on the problem rescaled by its first answer, polished by
    Newton's method with scipy's Lyapunov solver, agrees with the 60-digit
    solution to 1e-14, so that is the oracle there.
    """
    A, B = _preset_model(name)
    n, m = B.shape
    for Q, R in ((np.eye(n), 1e-12 * np.eye(m)), (1e14 * np.eye(n), np.eye(m))):
        K, P, E = lqr(A, B, Q, R)
        Kc, Pc, Ec = control.lqr(A, B, Q, R)
        assert _rel(P, Pc) < 1e-6 and _rel(K, Kc) < 1e-3
        assert np.all(np.asarray(E).real < 0)
        # AᵀP + PA + Q - KᵀRK = 0 to rounding: only a K accurate to many digits satisfies it here.
        P, K = np.asarray(P), np.asarray(K)
        res = A.T @ P + P @ A + Q - K.T @ R @ K
        assert np.linalg.norm(res) < 1e-6 * (
            np.linalg.norm(Q) + 2 * np.linalg.norm(A) * np.linalg.norm(P) + np.linalg.norm(K.T @ R @ K)
        )
    B3 = B.copy()
    B3[3] = 1e-6
    Q, R = np.eye(n), np.eye(m)
    K, P, _ = lqr(A, B3, Q, R)
    P_ref = _scaled_python_control(A, B3, Q, R)
    assert _rel(P, P_ref) < 1e-6 and _rel(K, np.linalg.solve(R, B3.T @ P_ref)) < 1e-6


def test_an_unstable_mode_that_Q_does_not_see_is_solvable():
    """Only modes on the stability boundary need to be seen by Q; an unseen unstable one is stabilised anyway."""
    for A, B, Q in (
        (np.array([[1.0]]), np.array([[1.0]]), np.zeros((1, 1))),
        (np.diag([1.0, -1.0]), np.ones((2, 1)), np.diag([0.0, 1.0])),
    ):
        K, P, E = lqr(A, B, Q, np.eye(1))
        Kc, Pc, _ = control.lqr(A, B, Q, np.eye(1))
        assert _rel(K, Kc) < 1e-8 and _rel(P, Pc) < 1e-8 and np.all(np.asarray(E).real < 0)


def test_lqr_and_dlqr_with_a_cross_weight_equal_python_control():
    rng = np.random.default_rng(21)
    for trial in range(4):
        n, m = 3, 2
        A, B = rng.normal(size=(n, n)), rng.normal(size=(n, m))
        W = rng.normal(size=(n + m, n + m))
        W = W @ W.T + 0.1 * np.eye(n + m)  # [[Q, N], [Nᵀ, R]] positive definite
        Q, N, R = W[:n, :n], W[:n, n:], W[n:, n:]
        K, P, E = lqr(A, B, Q, R, N)
        Kc, Pc, Ec = control.lqr(A, B, Q, R, N)
        assert _rel(K, Kc) < 1e-10 and _rel(P, Pc) < 1e-10, trial
        Ad = 1.2 * A / max(np.abs(np.linalg.eigvals(A)))
        K, P, E = dlqr(Ad, B, Q, R, N)
        Kc, Pc, Ec = control.dlqr(Ad, B, Q, R, N)
        assert _rel(K, Kc) < 1e-10 and _rel(P, Pc) < 1e-10, trial
    # Differentiable in N, against central differences (reverse mode, which also linearises the forward rule;
    # test_riccati_gradients_pass_check_grads checks forward mode of the same custom_jvp).
    check_grads(jax.jit(lambda N_: lqr(A, B, Q, R, N_).K), (N,), order=1, modes=["rev"], rtol=1e-5, atol=1e-7)
    check_grads(jax.jit(lambda N_: dlqr(Ad, B, Q, R, N_).K), (N,), order=1, modes=["rev"], rtol=1e-5, atol=1e-7)
    with pytest.raises(ValueError, match=r"N: the joint weight \[\[Q, N\], \[Nᵀ, R\]\] must be positive semidefinite"):
        lqr(A, B, Q, R, 10 * np.ones((n, m)))


def test_statespace_arguments_as_python_control():
    A, B = (np.asarray(M) for M in pj.linearize(reaction_wheel_004(viscous=0.0, coulomb=0.0)))
    sys = control.ss(A, B, C_004, np.zeros((2, 1)))
    Q, R = np.eye(4), np.eye(1)
    RN = np.diag([1e-6, 1e-5])
    for ours, theirs in (
        (lqr(sys, Q, R), control.lqr(sys, Q, R)),
        (lqe(sys, np.eye(1), RN), control.lqe(sys, np.eye(1), RN)),
    ):
        assert _rel(ours.K, theirs[0]) < 1e-8 and _rel(ours.P, theirs[1]) < 1e-8
    sysd = control.c2d(sys, 0.01)
    for ours in (dlqr(sysd, Q, R), lqr(sysd, Q, R)):  # a discrete sys given to lqr is a dlqr, as in python-control
        Kc, Pc, _ = control.dlqr(sysd, Q, R)
        assert _rel(ours.K, Kc) < 1e-8 and _rel(ours.P, Pc) < 1e-8
    assert _rel(place(sys, POLES_004), control.acker(A, B, POLES_004)) < 1e-8
    with pytest.raises(ValueError, match="dlqr: sys must be a discrete-time system"):
        dlqr(sys, Q, R)
    with pytest.raises(ValueError, match="lqe: sys must be a continuous-time system"):
        lqe(sysd, np.eye(1), np.eye(2))
    with pytest.raises(ValueError, match="sys must be a state-space system"):
        lqr(control.tf([1.0], [1.0, 2.0, 1.0]), np.eye(2), np.eye(1))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        # Exactly singular ([9, 3] = 3 [3, 1]); its computed eigenvalues are 1e-16 and 10, both "positive".
        (dict(B=np.eye(2), R=np.array([[9.0, 3.0], [3.0, 1.0]])), "R must be positive definite, but it is singular"),
        # The oscillator's modes at ±1j, unseen by Q = 0: the Hamiltonian has them, no stabilising solution.
        (
            dict(A=np.array([[0.0, 1.0], [-1.0, 0.0]]), Q=np.zeros((2, 2))),
            r"\(Q, A\) is not detectable on the stability boundary: the mode of A at 0(\+|-)1j",
        ),
        # A double integrator weighted on velocity only: the position mode at 0 is unseen.
        (dict(Q=np.diag([0.0, 1.0])), r"\(Q, A\) is not detectable on the stability boundary: the mode of A at 0 "),
    ],
)
def test_lqr_names_singular_R_and_undetectable_boundary_modes(kwargs, match):
    args = dict(A=np.array([[0.0, 1.0], [0.0, 0.0]]), B=np.array([[0.0], [1.0]]), Q=np.eye(2), R=np.eye(1))
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        lqr(**args)


def test_dlqr_names_an_undetectable_mode_on_the_unit_circle():
    c, s = np.cos(0.3), np.sin(0.3)
    with pytest.raises(ValueError, match=r"not detectable on the stability boundary.*unit circle"):
        dlqr(np.array([[c, -s], [s, c]]), np.array([[0.0], [1.0]]), np.zeros((2, 2)), np.eye(1))


def test_estimator_errors_speak_of_A_and_C():
    A = np.diag([1.0, -1.0])
    C = np.array([[0.0, 1.0]])  # does not see the unstable mode
    with pytest.raises(ValueError, match=r"lqe: \(A, C\) is not detectable: the mode of A at 1"):
        lqe(A, np.eye(2), C, np.eye(2), np.eye(1))
    with pytest.raises(ValueError, match=r"observer_gain: \(A, C\) is not observable"):
        observer_gain(A, C, [-1.0, -2.0])
    with pytest.raises(ValueError, match=r"observer_gain_dyadic: \(A, directionᵀ C\) is not observable"):
        observer_gain_dyadic(A, C, [-1.0, -2.0])


def test_place_warns_when_the_placed_poles_are_inaccurate():
    from pendjax.design import PlacementAccuracyWarning, placement_error

    A, B = (np.asarray(M) for M in pj.linearize(cartpole_000()))
    poles = [-1e4, -1e4 - 1, -1e4 - 2, -1e4 - 3]
    with pytest.warns(PlacementAccuracyWarning, match=r"placed poles are inaccurate.*characteristic polynomial"):
        K = place(A, B, poles)
    assert issubclass(PlacementAccuracyWarning, UserWarning)
    assert placement_error(A, B, K, poles) > 0.1
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error", PlacementAccuracyWarning)
        place(A, B, [-10.0, -11.0, -12.0, -13.0])  # an ordinary design stays silent


def test_jitted_place_checks_the_pole_count():
    A, B = (np.asarray(M) for M in pj.linearize(cartpole_000()))
    with pytest.raises(ValueError, match=r"poles must have 4 entries \(one per state\), got shape \(3,\)"):
        jax.jit(place)(A, B, jnp.array([-1.0, -2.0, -3.0]))
    with pytest.raises(ValueError, match="poles must have 4 entries"):
        jax.jit(acker)(A, B, jnp.array([-1.0, -2.0, -3.0]))


# ---------------------------------------------------------------- Lyapunov and Stein, against scipy


def _stable(F, margin=0.5):
    """F shifted left so that its rightmost eigenvalue is at -margin."""
    return F - (np.max(np.linalg.eigvals(F).real) + margin) * np.eye(F.shape[0])


def _lyapunov_cases():
    rng = np.random.default_rng(8)
    # scipy's own test matrices (its issue 4176, and Kitagawa's 1977 example, shifted to be stable).
    kitagawa = np.array([[3, 9, 5, 1, 4], [1, 2, 3, 8, 4], [4, 6, 6, 6, 3], [1, 5, 2, 0, 7], [5, 3, 3, 1, 5]], float)
    kitagawa_q = np.array([[2, 4, 1, 0, 1], [4, 1, 0, 2, 0], [1, 0, 3, 0, 3], [0, 2, 0, 1, 0], [1, 0, 3, 0, 4]], float)
    cases = [(np.array([[0.0, 1.0], [-0.5, -1.0]]), np.outer([0.0, 3.0], [0.0, 3.0])), (_stable(kitagawa), kitagawa_q)]
    E = rng.normal(size=(12, 12))
    cases.append((_stable(rng.normal(size=(12, 12))), E + E.T))
    return cases


def test_lyapunov_and_stein_equal_scipy_to_its_own_test_tolerance():
    """scipy's tests accept a residual of 6 decimals; these agree with scipy's solution to that and to 1e-10 relative."""
    from scipy.linalg import solve_continuous_lyapunov, solve_discrete_lyapunov

    for F, E in _lyapunov_cases():
        X = np.asarray(pj.design.lyapunov(F, E))
        np.testing.assert_array_almost_equal(F.T @ X + X @ F, -E)
        X_sp = solve_continuous_lyapunov(F.T, -E)
        np.testing.assert_array_almost_equal(X, X_sp)
        assert _rel(X, X_sp) < 1e-10
        Fd = 0.9 * F / np.max(np.abs(np.linalg.eigvals(F)))
        Xd = np.asarray(pj.design.stein(Fd, E))
        np.testing.assert_array_almost_equal(Fd.T @ Xd @ Fd - Xd, -E)
        Xd_sp = solve_discrete_lyapunov(Fd.T, E)
        assert _rel(Xd, Xd_sp) < 1e-10
    # Not stable: NaN, a flag that works under jit, rather than a wrong solution.
    assert np.all(np.isnan(pj.design.lyapunov(np.eye(2), np.eye(2))))
    assert np.all(np.isnan(pj.design.stein(1.1 * np.eye(2), np.eye(2))))


def test_lyapunov_and_stein_gradients_pass_check_grads():
    rng = np.random.default_rng(9)
    F = _stable(rng.normal(size=(3, 3)))
    E = rng.normal(size=(3, 3))
    Fd = 0.8 * F / np.max(np.abs(np.linalg.eigvals(F)))
    check_grads(jax.jit(pj.design.lyapunov), (F, E), order=1, modes=["fwd", "rev"], rtol=1e-6)
    check_grads(jax.jit(pj.design.stein), (Fd, E), order=1, modes=["fwd", "rev"], rtol=1e-6)


def test_riccati_equals_scipy_to_its_own_test_tolerance():
    """scipy checks its CARE/DARE residuals to a number of decimals per benchmark problem; on this one ours is
    no larger than scipy's own (the 10 decimals below are what both meet), and the solutions agree to 1e-10."""
    from scipy.linalg import solve_continuous_are, solve_discrete_are

    rng = np.random.default_rng(10)
    A, B, Q, R = _random_lqr_problem(rng, 8, 2)

    def care_res(P):
        return A.T @ P + P @ A - P @ B @ np.linalg.solve(R, B.T @ P) + Q

    P, P_sp = np.asarray(care(A, B, Q, R)), solve_continuous_are(A, B, Q, R)
    np.testing.assert_array_almost_equal(care_res(P), np.zeros_like(P), decimal=10)
    assert np.abs(care_res(P)).max() <= 2 * np.abs(care_res(P_sp)).max() and _rel(P, P_sp) < 1e-10
    Ad = 1.2 * A / max(np.abs(np.linalg.eigvals(A)))

    def dare_res(P):
        return Ad.T @ P @ Ad - P - Ad.T @ P @ B @ np.linalg.solve(R + B.T @ P @ B, B.T @ P @ Ad) + Q

    P, P_sp = np.asarray(dare(Ad, B, Q, R)), solve_discrete_are(Ad, B, Q, R)
    np.testing.assert_allclose(dare_res(P), np.zeros_like(P), atol=1.5e-12)
    assert np.abs(dare_res(P)).max() <= 2 * np.abs(dare_res(P_sp)).max() and _rel(P, P_sp) < 1e-10


def test_no_n_squared_by_n_squared_arrays_are_built():
    """Every intermediate of the Lyapunov, Stein and Riccati solves (and gradients) has O(n²) entries, not n⁴."""
    n = 30
    F, E = jnp.eye(n) * -1.0, jnp.eye(n)
    B, R = jnp.ones((n, 1)), jnp.eye(1)

    def largest(fn, *args):
        sizes = []

        def visit(jaxpr):
            for eqn in jaxpr.eqns:
                sizes.extend(int(np.prod(v.aval.shape)) for v in eqn.outvars if hasattr(v.aval, "shape"))
                for sub in jax.extend.core.jaxprs_in_params(eqn.params):
                    visit(sub)

        visit(jax.make_jaxpr(fn)(*args).jaxpr)
        return max(sizes)

    limit = 8 * n * n  # the 2n×2n pencil, with room; the Kronecker form would be n⁴ = 810,000
    for fn, args in (
        (pj.design.lyapunov, (F, E)),
        (pj.design.stein, (0.5 * F, E)),
        (care, (F, B, E, R)),
        (dare, (0.5 * F, B, E, R)),
        (jax.grad(lambda F_: jnp.sum(care(F_, B, E, R))), (F,)),
    ):
        assert largest(fn, *args) <= limit


# ---------------------------------------------------------------- the eager (numpy) and the jitted solve


def _compiles():
    """A list that collects the XLA compilations while the returned context is open."""
    import contextlib

    @contextlib.contextmanager
    def counting():
        seen = []

        def listener(event, duration, **_):
            if event == "/jax/core/compile/backend_compile_duration":
                seen.append(duration)

        jax.monitoring.register_event_duration_secs_listener(listener)
        try:
            yield seen
        finally:
            jax.monitoring.unregister_event_duration_listener(listener)

    return counting()


def _agree(eager, traced, rtol):
    """K, P and E of two LQRResults equal to ``rtol`` relative to each one's largest entry."""
    for name in ("K", "P"):
        assert _rel(getattr(eager, name), getattr(traced, name)) < rtol, name
    e, t = np.sort_complex(np.asarray(eager.E)), np.sort_complex(np.asarray(traced.E))
    assert np.max(np.abs(e - t)) < rtol * np.max(np.abs(t)), "E"


@pytest.mark.parametrize("name", PRESET_NAMES)
def test_eager_lqr_dlqr_lqe_equal_the_jitted_solve_to_rounding(name):
    """Concrete inputs are solved in numpy, traced ones by the jitted solve: the same algorithm, so the same
    K, P and E to rounding, in float64 and float32, with a cross weight too (measured: 1e-14 relative or
    better, 7e-12 on 004 with the cross weight, whose Q - N R⁻¹ Nᵀ is nearly singular); and the eager call
    compiles nothing (a first call in a fresh process costs milliseconds)."""
    A, B = _preset_model(name)
    n, m = B.shape
    Ad, Bd = (np.asarray(M) for M in pj.c2d(A, B, 0.01))
    Q, R, N = np.diag(np.linspace(1.0, 3.0, n)), np.eye(m), 0.1 * np.ones((n, m))
    C, G = np.eye(n)[: n // 2], np.eye(n)  # the positions
    cases = [
        (lqr, (A, B, Q, R)),
        (lqr, (A, B, Q, R, N)),
        (dlqr, (Ad, Bd, Q, R)),
        (dlqr, (Ad, Bd, Q, R, N)),
        (lqe, (A, G, C, np.eye(n), np.eye(n // 2))),
    ]
    for solve, args in cases:
        with _compiles() as seen:
            eager = solve(*args)
        assert not seen, f"{solve.__name__}: the eager path compiled {len(seen)} program(s)"
        assert isinstance(eager.K, jax.Array) and eager.E.dtype == jnp.complex128
        traced = jax.jit(solve)(*args)
        _agree(eager, traced, 1e-10)
    eager32 = lqr(*(np.asarray(M, np.float32) for M in (A, B, Q, R)))
    traced32 = jax.jit(lqr)(*(np.asarray(M, np.float32) for M in (A, B, Q, R)))
    assert eager32.K.dtype == jnp.float32 and eager32.E.dtype == jnp.complex64
    _agree(eager32, traced32, 1e-4)


def test_eager_lqr_on_random_systems_equals_the_jitted_solve_and_fails_alike():
    rng = np.random.default_rng(26)
    jitted = jax.jit(lambda *a: lqr(*a))
    for trial in range(40):
        A, B, Q, R = _random_lqr_problem(rng, 2 + trial % 5, 1 + trial % 3)
        _agree(lqr(A, B, Q, R), jitted(A, B, Q, R), 1e-10)
    # A problem without a stabilising solution: the eager path flags it as the jitted one does.
    import importlib

    L = importlib.import_module("pendjax.design.lqr")
    A, B, Q, R = np.diag([1.0, -1.0]), np.array([[0.0], [1.0]]), np.eye(2), np.eye(1)  # the mode at 1 is unreachable
    _, d_eager = L._solve_numpy(A, B, Q, R, None, False)
    _, d_jit = L._lqr_core(*(jnp.asarray(M) for M in (A, B, Q, R)), None)
    assert not bool(d_eager.ok) and not bool(d_jit.ok)
    with pytest.raises(ValueError, match="not stabilizable"):
        lqr(A, B, Q, R)


def test_eager_place_compiles_one_program_and_is_the_jitted_one():
    """place on concrete inputs runs Ackermann's formula as one jitted program (its operations eagerly would each
    compile): once per shape and dtype, and the gain is the one a traced call gets, bit for bit."""
    A, B = (np.asarray(M) for M in cartpole_000().linear_model())
    poles = np.array([-3.0, -3.5, -4.0, -4.5])  # poles no other test uses: the program may be compiled already
    with _compiles() as seen:
        K = place(A, B, poles)
        K_again = place(A, B, poles + 0.25)
    assert len(seen) <= 1
    np.testing.assert_array_equal(K, jax.jit(place)(A, B, poles))
    np.testing.assert_array_equal(K_again, acker(A, B, poles + 0.25))
