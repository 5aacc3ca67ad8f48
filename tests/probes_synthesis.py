"""Bad (and merely unusual) inputs to the synthesis API: lqr, dlqr, lqe, place, acker, observer gains,
the Lyapunov/Stein/Riccati solvers and the pole parametrisation.

Most probes are on a double integrator (2 states, 1 input), so the accepted
ones share a few compiled programs; values that are wrong are caught before
anything is compiled.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from pendjax.design import PlacementAccuracyWarning
from probes import accepts, raises, warns

V = ValueError

# The double integrator: K = [1, √3] for Q = I, R = 1.
A2 = np.array([[0.0, 1.0], [0.0, 0.0]])
B2 = np.array([[0.0], [1.0]])
Q2, R1 = np.eye(2), np.eye(1)
K_DI = np.array([[1.0, np.sqrt(3.0)]])
# A discretised double integrator for dlqr, and an unstable/stable pair with the unstable mode unreachable.
AD = np.array([[1.0, 0.1], [0.0, 1.0]])
BD = np.array([[0.005], [0.1]])
A_SPLIT = np.diag([1.0, -1.0])
C_STABLE_ONLY = np.array([[0.0, 1.0]])
ROT = np.array([[np.cos(0.3), -np.sin(0.3)], [np.sin(0.3), np.cos(0.3)]])


def _design():
    import pendjax.design as d

    return d


def lqr(*a, **k):
    return _design().lqr(*a, **k)


def dlqr(*a, **k):
    return _design().dlqr(*a, **k)


def lqe(*a, **k):
    return _design().lqe(*a, **k)


def place(*a, **k):
    return _design().place(*a, **k)


def _close(K, want, rtol=1e-8):
    K = np.asarray(K)
    return K.shape == np.shape(want) and np.allclose(K, want, rtol=rtol, atol=0)


def _is_di_gain(res, rtol=1e-8):
    return _close(res.K, K_DI, rtol)


@functools.cache
def _sys_c():
    import control

    return control.ss(A2, B2, np.array([[1.0, 0.0]]), 0.0)


@functools.cache
def _sys_d():
    import control

    return control.ss(AD, BD, np.array([[1.0, 0.0]]), 0.0, 0.1)


def _poly_ok(A, B, K, poles):
    got = np.poly(np.asarray(A) - np.asarray(B) @ np.asarray(K))
    return np.allclose(got, np.real(np.poly(poles)), rtol=1e-8, atol=1e-8)


def _jit_diag_flags_unstabilizable():
    d = _design()
    A, B = np.diag([1.0, -1.0]), np.array([[0.0], [1.0]])

    @jax.jit
    def solve(A_):
        P = d.care(A_, B, Q2, R1)
        return d.lqr_diagnostics(A_, B, Q2, R1, P)

    return solve(A)


def _pole_parametrization(**kw):
    from pendjax.design import PoleParametrization

    return PoleParametrization(**kw)


PROBES = [
    # ------------------------------------------------------------------ lqr: shapes, values, types
    raises("lqr-A-not-square", lambda: lqr(np.zeros((2, 3)), B2, Q2, R1), V, r"A must be square, got shape \(2, 3\)"),
    raises("lqr-A-3d", lambda: lqr(np.zeros((2, 2, 2)), B2, Q2, R1), V, r"A must be a matrix, got shape \(2, 2, 2\)"),
    raises("lqr-A-nan", lambda: lqr(np.array([[np.nan, 1.0], [0.0, 0.0]]), B2, Q2, R1), V, r"A must be finite"),
    raises("lqr-B-inf", lambda: lqr(A2, np.array([[0.0], [np.inf]]), Q2, R1), V, r"B must be finite"),
    raises(
        "lqr-B-wrong-rows", lambda: lqr(A2, np.zeros((3, 1)), Q2, R1), V, r"B must have shape \(2, 1\), got \(3, 1\)"
    ),
    raises("lqr-Q-wrong-shape", lambda: lqr(A2, B2, np.eye(3), R1), V, r"Q must have shape \(2, 2\), got \(3, 3\)"),
    raises("lqr-R-wrong-shape", lambda: lqr(A2, B2, Q2, np.eye(2)), V, r"R must have shape \(1, 1\), got \(2, 2\)"),
    raises(
        "lqr-Q-not-symmetric", lambda: lqr(A2, B2, np.array([[1.0, 1.0], [0.0, 1.0]]), R1), V, r"Q must be symmetric"
    ),
    raises(
        "lqr-Q-indefinite",
        lambda: lqr(A2, B2, np.diag([1.0, -1.0]), R1),
        V,
        r"Q must be positive semidefinite \(smallest eigenvalue -1\)",
    ),
    raises(
        "lqr-R-negative", lambda: lqr(A2, B2, Q2, -R1), V, r"R must be positive definite \(smallest eigenvalue -1\)"
    ),
    raises("lqr-R-zero", lambda: lqr(A2, B2, Q2, 0.0), V, r"R must be positive definite"),
    raises(
        "lqr-R-not-symmetric",
        lambda: lqr(A2, np.eye(2), Q2, np.array([[1.0, 2.0], [0.0, 1.0]])),
        V,
        r"R must be symmetric",
    ),
    # [[9, 3], [3, 1]] is exactly singular but its computed eigenvalues are 1e-16 and 10.
    raises(
        "lqr-R-singular-by-rounding",
        lambda: lqr(A2, np.eye(2), Q2, np.array([[9.0, 3.0], [3.0, 1.0]])),
        V,
        r"R must be positive definite, but it is singular to rounding",
    ),
    raises("lqr-A-string", lambda: lqr("A", B2, Q2, R1), V, r"A must be a real matrix"),
    raises("lqr-Q-strings", lambda: lqr(A2, B2, [["1", "0"], ["0", "1"]], R1), V, r"Q must be a real matrix.*dtype"),
    raises("lqr-A-complex", lambda: lqr(A2 + 1j, B2, Q2, R1), V, r"A must be a real matrix.*complex"),
    raises("lqr-A-None", lambda: lqr(None, B2, Q2, R1), V, r"A must be a real matrix"),
    raises("lqr-B-ragged", lambda: lqr(A2, [[0.0], [1.0, 2.0]], Q2, R1), V, r"B must be a real matrix"),
    raises("lqr-missing-R", lambda: lqr(A2, B2, Q2), TypeError, r"lqr needs Q and R"),
    raises(
        "lqr-N-wrong-shape",
        lambda: lqr(A2, B2, Q2, R1, np.zeros((3, 1))),
        V,
        r"N must have shape \(2, 1\), got \(3, 1\)",
    ),
    raises("lqr-N-nan", lambda: lqr(A2, B2, Q2, R1, np.array([[np.nan], [0.0]])), V, r"N must be finite"),
    raises(
        "lqr-N-unbounded-cost",
        lambda: lqr(A2, B2, Q2, R1, np.array([[5.0], [0.0]])),
        V,
        r"N: the joint weight \[\[Q, N\], \[Nᵀ, R\]\] must be positive semidefinite",
    ),
    # ------------------------------------------------------------------ lqr: problems without a stabilising solution
    raises(
        "lqr-unstabilizable",
        lambda: lqr(A_SPLIT, B2, Q2, R1),
        V,
        r"lqr: \(A, B\) is not stabilizable: the mode of A at 1 .* can't be moved by the input B",
    ),
    raises(
        "lqr-undetectable-integrator",
        lambda: lqr(A2, B2, np.diag([0.0, 1.0]), R1),
        V,
        r"\(Q, A\) is not detectable on the stability boundary: the mode of A at 0 .*not seen by Q",
    ),
    raises(
        "lqr-undetectable-oscillator",
        lambda: lqr(np.array([[0.0, 1.0], [-1.0, 0.0]]), B2, np.zeros((2, 2)), R1),
        V,
        r"\(Q, A\) is not detectable on the stability boundary: the mode of A at 0[+-]1j",
    ),
    raises(
        "lqr-transfer-function",
        lambda: lqr(__import__("control").tf([1.0], [1.0, 1.0]), Q2, R1),
        V,
        r"lqr: sys must be a state-space system \(control.StateSpace\), got TransferFunction",
    ),
    # ------------------------------------------------------------------ lqr: accepted inputs
    accepts("lqr-lists", lambda: lqr([[0, 1], [0, 0]], [[0], [1]], [[1, 0], [0, 1]], [[1]]), _is_di_gain),
    accepts("lqr-tuples", lambda: lqr(((0.0, 1.0), (0.0, 0.0)), ((0.0,), (1.0,)), Q2, R1), _is_di_gain),
    accepts("lqr-numpy-scalar-R", lambda: lqr(A2, B2, Q2, np.float64(1.0)), _is_di_gain),
    accepts("lqr-python-scalar-R", lambda: lqr(A2, B2, Q2, 1), _is_di_gain),
    accepts("lqr-1d-B-is-a-column", lambda: lqr(A2, [0.0, 1.0], Q2, R1), _is_di_gain),
    accepts(
        "lqr-float32-gives-float32",
        lambda: lqr(*(np.asarray(M, np.float32) for M in (A2, B2, Q2, R1))),
        lambda r: r.K.dtype == jnp.float32 and _is_di_gain(r, rtol=1e-5),
    ),
    accepts("lqr-jax-arrays", lambda: lqr(jnp.asarray(A2), jnp.asarray(B2), jnp.eye(2), jnp.eye(1)), _is_di_gain),
    # An unstable mode that Q does not see is still stabilised (only boundary modes must be seen).
    accepts(
        "lqr-unstable-mode-unseen-by-Q",
        lambda: lqr([[1.0]], [[1.0]], [[0.0]], [[1.0]]),
        lambda r: _close(r.K, [[2.0]]) and _close(r.P, [[2.0]]),
    ),
    accepts("lqr-zero-cross-weight", lambda: lqr(A2, B2, Q2, R1, np.zeros((2, 1))), _is_di_gain),
    accepts("lqr-under-jit", lambda: jax.jit(lambda A_: lqr(A_, B2, Q2, R1).K)(A2), lambda K: _close(K, K_DI)),
    accepts(
        "lqr-under-grad-no-concretization-error",
        lambda: jax.grad(lambda q: jnp.sum(lqr(A2, B2, jnp.diag(q), R1).K))(jnp.ones(2)),
        lambda g: bool(np.all(np.isfinite(np.asarray(g)))),
    ),
    accepts("lqr-diagnostics-flag-under-jit", _jit_diag_flags_unstabilizable, lambda d: not bool(d.ok)),
    accepts("lqr-statespace", lambda: lqr(_sys_c(), Q2, R1), _is_di_gain),
    # python-control's rule: a discrete-time sys given to lqr is solved as dlqr.
    accepts(
        "lqr-discrete-statespace-is-dlqr",
        lambda: lqr(_sys_d(), Q2, R1),
        lambda r: float(np.max(np.abs(np.asarray(r.E)))) < 1,
    ),
    # ------------------------------------------------------------------ dlqr
    raises(
        "dlqr-continuous-statespace",
        lambda: dlqr(_sys_c(), Q2, R1),
        V,
        r"dlqr: sys must be a discrete-time system \(sys.dt is 0",
    ),
    raises(
        "dlqr-unstabilizable",
        lambda: dlqr(np.diag([1.5, 0.5]), B2, Q2, R1),
        V,
        r"dlqr: \(A, B\) is not stabilizable: the mode of A at 1.5",
    ),
    raises(
        "dlqr-undetectable-on-unit-circle",
        lambda: dlqr(ROT, B2, np.zeros((2, 2)), R1),
        V,
        r"\(Q, A\) is not detectable on the stability boundary.*\(on the unit circle\)",
    ),
    raises("dlqr-R-negative", lambda: dlqr(AD, BD, Q2, -R1), V, r"R must be positive definite"),
    raises("dlqr-missing-Q", lambda: dlqr(AD, BD), TypeError, r"dlqr needs Q and R"),
    accepts(
        "dlqr-float32-gives-float32",
        lambda: dlqr(*(np.asarray(M, np.float32) for M in (AD, BD, Q2, R1))),
        lambda r: r.K.dtype == jnp.float32 and float(np.max(np.abs(np.asarray(r.E)))) < 1,
    ),
    # ------------------------------------------------------------------ lqe (the dual problem, in its own words)
    raises(
        "lqe-undetectable",
        lambda: lqe(A_SPLIT, np.eye(2), C_STABLE_ONLY, np.eye(2), R1),
        V,
        r"lqe: \(A, C\) is not detectable: the mode of A at 1 .* not seen by the output C",
    ),
    raises(
        "lqe-QN-wrong-shape",
        lambda: lqe(A2, np.eye(2), [[1.0, 0.0]], np.eye(3), R1),
        V,
        r"QN must have shape \(2, 2\), got \(3, 3\)",
    ),
    raises(
        "lqe-QN-indefinite",
        lambda: lqe(A2, np.eye(2), [[1.0, 0.0]], np.diag([1.0, -1.0]), R1),
        V,
        r"QN must be positive semidefinite",
    ),
    raises(
        "lqe-RN-negative", lambda: lqe(A2, np.eye(2), [[1.0, 0.0]], np.eye(2), -R1), V, r"RN must be positive definite"
    ),
    raises(
        "lqe-C-wrong-columns",
        lambda: lqe(A2, np.eye(2), [[1.0, 0.0, 0.0]], np.eye(2), R1),
        V,
        r"C must have shape \(1, 2\), got \(1, 3\)",
    ),
    raises("lqe-missing-RN", lambda: lqe(A2, np.eye(2), [[1.0, 0.0]], np.eye(2)), TypeError, r"lqe needs"),
    raises("lqe-discrete-statespace", lambda: lqe(_sys_d(), R1, R1), V, r"lqe: sys must be a continuous-time system"),
    accepts(
        "lqe-1d-C-is-one-output",
        lambda: lqe(A2, np.eye(2), [1.0, 0.0], np.eye(2), R1),
        lambda r: np.asarray(r.K).shape == (2, 1) and bool(np.all(np.asarray(r.E).real < 0)),
    ),
    accepts("lqe-statespace", lambda: lqe(_sys_c(), R1, R1), lambda r: np.asarray(r.K).shape == (2, 1)),
    # ------------------------------------------------------------------ place / acker
    raises(
        "place-too-few-poles",
        lambda: place(A2, B2, [-1.0]),
        V,
        r"poles must have 2 entries \(one per state\), got shape \(1,\)",
    ),
    raises(
        "place-jit-too-few-poles",
        lambda: jax.jit(place)(A2, B2, jnp.array([-1.0])),
        V,
        r"poles must have 2 entries \(one per state\), got shape \(1,\)",
    ),
    raises(
        "acker-jit-too-many-poles",
        lambda: jax.jit(_design().acker)(A2, B2, jnp.array([-1.0, -2.0, -3.0])),
        V,
        r"poles must have 2 entries",
    ),
    raises(
        "place-poles-2d", lambda: place(A2, B2, [[-1.0, -2.0]]), V, r"poles must have 2 entries .*got shape \(1, 2\)"
    ),
    raises(
        "place-complex-pole-without-conjugate",
        lambda: place(A2, B2, [-1 + 1j, -2.0]),
        V,
        r"poles: complex pole \(-1\+1j\) has no conjugate partner",
    ),
    raises("place-nan-pole", lambda: place(A2, B2, [np.nan, -1.0]), V, r"poles must be finite"),
    raises("place-string-poles", lambda: place(A2, B2, "fast"), V, r"poles must be an array of numbers"),
    raises("place-two-inputs", lambda: place(A2, np.eye(2), [-1.0, -2.0]), V, r"place handles single-input systems"),
    raises(
        "place-uncontrollable",
        lambda: place(np.diag([1.0, 2.0]), [[1.0], [0.0]], [-1.0, -2.0]),
        V,
        r"place: \(A, B\) is not controllable: the controllability matrix has rank 1 < 2",
    ),
    raises("place-A-not-square", lambda: place(np.zeros((2, 3)), B2, [-1.0, -2.0]), V, r"A must be square"),
    raises("place-B-nan", lambda: place(A2, [[0.0], [np.nan]], [-1.0, -2.0]), V, r"B must be finite"),
    raises("place-missing-poles", lambda: place(A2, B2), TypeError, r"place needs the poles"),
    warns(
        "place-ill-conditioned-controllability",
        lambda: place(np.diag([1.0, 1.0 + 1e-12, -2.0]), np.ones((3, 1)), [-1.0, -2.0, -3.0]),
        RuntimeWarning,
        r"place: the controllability matrix is ill-conditioned",
    ),
    warns(
        "place-inaccurate-poles",
        lambda: place(np.diag([1.0, 1.0 + 1e-12, -2.0]), np.ones((3, 1)), [-1.0, -2.0, -3.0]),
        PlacementAccuracyWarning,
        r"place: the placed poles are inaccurate: the characteristic polynomial .* differs",
    ),
    accepts(
        "place-lists-and-repeated-poles",
        lambda: place([[0, 1], [0, 0]], [[0], [1]], [-2.0, -2.0]),
        lambda K: _poly_ok(A2, B2, K, [-2.0, -2.0]),
    ),
    accepts(
        "place-conjugate-pair",
        lambda: place(A2, B2, np.array([-1 + 2j, -1 - 2j])),
        lambda K: _poly_ok(A2, B2, K, [-1 + 2j, -1 - 2j]),
    ),
    accepts("place-statespace", lambda: place(_sys_c(), [-2.0, -3.0]), lambda K: _poly_ok(A2, B2, K, [-2.0, -3.0])),
    accepts(
        "place-float32-gives-float32",
        lambda: place(A2.astype(np.float32), B2.astype(np.float32), [-2.0, -3.0]),
        lambda K: K.dtype == jnp.float32,
    ),
    # ------------------------------------------------------------------ observer gains (speak of (A, C))
    raises(
        "observer-two-outputs",
        lambda: _design().observer_gain(A2, np.eye(2), [-1.0, -2.0]),
        V,
        r"observer_gain handles one output \(C of shape \(1, n\)\)",
    ),
    raises(
        "observer-unobservable",
        lambda: _design().observer_gain(A_SPLIT, C_STABLE_ONLY, [-1.0, -2.0]),
        V,
        r"observer_gain: \(A, C\) is not observable: the observability matrix has rank 1 < 2",
    ),
    raises(
        "observer-dyadic-unobservable",
        lambda: _design().observer_gain_dyadic(A_SPLIT, np.vstack([C_STABLE_ONLY] * 2), [-1.0, -2.0]),
        V,
        r"observer_gain_dyadic: \(A, directionᵀ C\) is not observable",
    ),
    raises(
        "observer-C-wrong-columns",
        lambda: _design().observer_gain(A2, [[1.0, 0.0, 0.0]], [-1.0, -2.0]),
        V,
        r"C must have shape \(p, 2\)",
    ),
    raises(
        "observer-too-few-poles",
        lambda: _design().observer_gain(A2, [[1.0, 0.0]], [-1.0]),
        V,
        r"poles must have 2 entries",
    ),
    raises(
        "place-dyadic-direction-shape",
        lambda: _design().place_dyadic(A2, np.eye(2), [-1.0, -2.0], direction=[1.0]),
        V,
        r"direction must have shape \(2,\), got \(1,\)",
    ),
    raises(
        "block-observer-not-a-partition",
        lambda: _design().block_observer_gain(np.eye(2), np.eye(2), [(0,), (0,)], [[-1.0], [-2.0]]),
        V,
        r"blocks must partition the 2 states",
    ),
    accepts(
        "observer-1d-C",
        lambda: _design().observer_gain(A2, [1.0, 0.0], [-3.0, -4.0]),
        lambda L: _poly_ok(A2.T, np.array([[1.0], [0.0]]), np.asarray(L).T, [-3.0, -4.0]),
    ),
    # ---------------------------------------------------------------- Lyapunov / Stein / Riccati (no checks: NaN flags)
    accepts(
        "lyapunov-unstable-F-is-nan",
        lambda: _design().lyapunov(np.eye(2), np.eye(2)),
        lambda X: bool(np.all(np.isnan(np.asarray(X)))),
    ),
    accepts(
        "stein-unstable-F-is-nan",
        lambda: _design().stein(2.0 * np.eye(2), np.eye(2)),
        lambda X: bool(np.all(np.isnan(np.asarray(X)))),
    ),
    accepts(
        "care-float32-gives-float32",
        lambda: _design().care(*(np.asarray(M, np.float32) for M in (A2, B2, Q2, R1))),
        lambda P: P.dtype == jnp.float32 and np.allclose(P, [[np.sqrt(3), 1], [1, np.sqrt(3)]], rtol=1e-5),
    ),
    # ------------------------------------------------------------------ pole parametrisation (to/from poles)
    raises(
        "poles-theta-wrong-shape",
        lambda: _pole_parametrization(n_real=2).to_poles(jnp.zeros(3)),
        V,
        r"theta must have shape \(2,\), got \(3,\)",
    ),
    raises(
        "poles-from-wrong-structure",
        lambda: _pole_parametrization(n_real=1, n_pairs=1).from_poles([-1.0, -2.0, -3.0]),
        V,
        r"poles: need 1 real poles and 1 conjugate pairs",
    ),
    raises(
        "poles-from-unstable",
        lambda: _pole_parametrization(n_real=2, margin=0.5).from_poles([-1.0, -0.1]),
        V,
        r"poles must have real part < -0.5",
    ),
    raises(
        "poles-unknown-kind",
        lambda: _pole_parametrization(n_real=2, kind="sorted"),
        V,
        r"PoleParametrization.kind must be one of",
    ),
]
