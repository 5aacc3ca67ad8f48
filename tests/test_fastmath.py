"""The fast sin/cos path: accuracy in ulps against an independent reference, derivatives, the switch."""

from decimal import Decimal, getcontext

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

import pendjax as pj
from pendjax import fastmath
from pendjax.controllers import presets
from pendjax.plants import cartpole_000, reaction_wheel_004

# An extended-precision reference where the platform has one (x86: 64-bit mantissa), else numpy's
# float64 functions, whose own error (< 1 ulp) is then added to the bounds.
_LONG = np.finfo(np.longdouble).eps < 1e-18
_SLACK = 0.0 if _LONG else 1.0


def _ulps(got, x, fn, dtype):
    """|got - fn(x)| in units of the spacing of dtype at the exact result."""
    ref = fn(x.astype(np.longdouble if _LONG else np.float64))
    spacing = np.spacing(np.abs(ref).astype(dtype)).astype(ref.dtype)
    return np.asarray(np.abs(got.astype(ref.dtype) - ref) / spacing, dtype=np.float64)


@pytest.mark.parametrize("dtype, span, bound", [
    (np.float64, 4.0, 2.0),       # the operating range of a pendulum angle
    (np.float64, 1e3, 2.0),
    (np.float64, 1e6, 3.0),       # 160,000 revolutions
    (np.float32, 4.0, 2.0),
    (np.float32, 100.0, 2.0),
])
def test_sincos_is_within_a_few_ulps(dtype, span, bound):
    rng = np.random.default_rng(7)
    x = rng.uniform(-span, span, 400_000).astype(dtype)
    x = np.concatenate([x, dtype(np.pi / 4) * np.arange(-8, 9, dtype=dtype)])  # quadrant boundaries
    s, c = (np.asarray(v) for v in jax.jit(fastmath.fast_sincos)(jnp.asarray(x)))
    assert s.dtype == dtype and c.dtype == dtype
    assert _ulps(s, x, np.sin, dtype).max() <= bound + _SLACK
    assert _ulps(c, x, np.cos, dtype).max() <= bound + _SLACK


def test_float32_far_from_the_operating_range():
    x = np.random.default_rng(3).uniform(-1e4, 1e4, 400_000).astype(np.float32)  # 1,600 revolutions
    s, c = (np.asarray(v) for v in fastmath.fast_sincos(jnp.asarray(x)))
    assert _ulps(s, x, np.sin, np.float32).max() <= 3.0 + _SLACK
    assert _ulps(c, x, np.cos, np.float32).max() <= 3.0 + _SLACK


def test_the_reduction_constants_sum_to_half_pi():
    getcontext().prec = 60

    def arctan_inv(n):
        x, term, total, k = Decimal(1) / n, Decimal(1) / n, Decimal(1) / n, 1
        while abs(term) > Decimal(10) ** -58:
            term *= -x * x
            total += term / (2 * k + 1)
            k += 1
        return total

    half_pi = (16 * arctan_inv(5) - 4 * arctan_inv(239)) / 2
    for dtype, tol, bits in ((np.float64, 1e-36, 33), (np.float32, 1e-19, 11)):
        parts = fastmath._SPLIT[np.dtype(dtype)]
        assert abs(half_pi - sum(Decimal(c) for c in parts)) < Decimal(tol)
        for c in parts[:-1]:  # few enough bits that k * c is exact
            mantissa = np.frexp(c)[0] * 2.0**bits
            assert mantissa == np.round(mantissa)
        assert all(np.asarray(c, dtype) == c for c in parts)


def test_derivatives_are_the_same_kernels_and_pass_check_grads():
    x = jnp.linspace(-20.0, 20.0, 41)
    s, c = fastmath.fast_sincos(x)
    ds = jax.vmap(jax.grad(lambda t: fastmath.fast_sincos(t)[0]))(x)
    dc = jax.vmap(jax.grad(lambda t: fastmath.fast_sincos(t)[1]))(x)
    np.testing.assert_array_equal(ds, c)
    np.testing.assert_array_equal(dc, -s)
    check_grads(lambda t: jnp.sum(fastmath.fast_sincos(t)[0] * fastmath.fast_sincos(2 * t)[1]), (x,), order=2,
                modes=("fwd", "rev"))


def test_rollouts_with_and_without_the_fast_path_agree_to_1e_12():
    plant, wheel = cartpole_000(), reaction_wheel_004()
    x0 = jnp.array([[0.0, a, 0.0, 0.0] for a in np.linspace(-0.5, 0.5, 16)])
    runs = {}
    for enabled in (True, False):
        with fastmath.fast_trig(enabled):
            runs[enabled] = (pj.simulate_batch(plant, presets.pole_placement_000(-10.0), x0, duration=2.0),
                             pj.simulate(wheel, presets.swing_up_004(), wheel.hanging().at[0].add(-0.05), duration=2.0))
    for fast, plain in zip(runs[True], runs[False]):
        scale = np.maximum(np.max(np.abs(np.asarray(plain.xs)), axis=-2, keepdims=True), 1e-300)
        assert np.max(np.abs(np.asarray(fast.xs) - np.asarray(plain.xs)) / scale) < 1e-12
        assert not np.array_equal(np.asarray(fast.xs), np.asarray(plain.xs))  # the switch did switch


def test_switch_is_part_of_the_compilation_key_and_checks_its_argument():
    plant = cartpole_000()
    x0 = jnp.array([0.0, 0.3, 0.0, 0.0])
    law = presets.pole_placement_000(-10.0)
    with fastmath.fast_trig(False):
        a = pj.simulate(plant, law, x0, duration=0.5).xs
    b = pj.simulate(plant, law, x0, duration=0.5).xs  # on again: must not reuse the plain program
    assert fastmath.fast_trig_enabled()
    assert not np.array_equal(np.asarray(a), np.asarray(b))
    with pytest.raises(ValueError, match="enabled must be True or False"):
        fastmath.set_fast_trig("no")
    assert fastmath.sincos(jnp.float32(1.0))[0].dtype == jnp.float32
