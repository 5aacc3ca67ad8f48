"""Differentiable classical synthesis: pole placement, Riccati-based LQR, observers.

Everything here is JAX: jit-able, vmappable over batches of designs and
differentiable (pole placement by Ackermann's formula; Riccati, Lyapunov and Stein
solutions by the implicit function theorem), in float64 or float32, on
any JAX backend (no Schur forms; no n²×n² systems). python-control is the oracle in the tests,
not the engine. Called eagerly on concrete numbers, ``lqr``, ``dlqr`` and ``lqe`` run the same
Riccati algorithm in numpy, and ``place``/``acker`` one jitted program, so that a first call in a
fresh process costs milliseconds to tenths of a second rather than seconds of compilation.
"""

from .lqr import LQRResult, RiccatiDiagnostics, dlqr, dlqr_diagnostics, lqe, lqr, lqr_diagnostics
from .observer import block_observer_gain, observer_gain, observer_gain_dyadic, place_dyadic
from .place import PlacementAccuracyWarning, acker, place, placement_error, poly_from_roots
from .poles import PoleParametrization
from .riccati import care, care_gain, care_newton, care_residual, dare, dare_gain, dare_residual, lyapunov, stein

__all__ = [
    "acker",
    "place",
    "poly_from_roots",
    "placement_error",
    "PlacementAccuracyWarning",
    "PoleParametrization",
    "lqr",
    "dlqr",
    "lqe",
    "LQRResult",
    "RiccatiDiagnostics",
    "lqr_diagnostics",
    "dlqr_diagnostics",
    "care",
    "care_gain",
    "dare",
    "dare_gain",
    "care_newton",
    "care_residual",
    "dare_residual",
    "lyapunov",
    "stein",
    "observer_gain",
    "observer_gain_dyadic",
    "place_dyadic",
    "block_observer_gain",
]
