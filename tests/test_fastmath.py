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


@pytest.mark.parametrize(
    "dtype, span, bound",
    [
        (np.float64, 4.0, 2.0),  # the operating range of a pendulum angle
        (np.float64, 1e3, 2.0),
        (np.float64, 1e6, 3.0),  # 160,000 revolutions
        (np.float32, 4.0, 2.0),
        (np.float32, 100.0, 2.0),
    ],
)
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
    check_grads(
        lambda t: jnp.sum(fastmath.fast_sincos(t)[0] * fastmath.fast_sincos(2 * t)[1]),
        (x,),
        order=2,
        modes=("fwd", "rev"),
    )


def test_rollouts_with_and_without_the_fast_path_agree_to_1e_12():
    plant, wheel = cartpole_000(), reaction_wheel_004()
    x0 = jnp.array([[0.0, a, 0.0, 0.0] for a in np.linspace(-0.5, 0.5, 16)])
    runs = {}
    for enabled in (True, False):
        with fastmath.fast_trig(enabled):
            runs[enabled] = (
                pj.simulate_batch(plant, presets.pole_placement_000(-10.0), x0, duration=2.0),
                pj.simulate(wheel, presets.swing_up_004(), wheel.hanging().at[0].add(-0.05), duration=2.0),
            )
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


# ---------------------------------------------------------------- the smooth kernels


def _reference(name, x):
    """Extended-precision (x86 long double) values of the smooth functions, computed with numpy."""
    xl = x.astype(np.longdouble if _LONG else np.float64)
    return {
        "exp": np.exp,
        "expm1": np.expm1,
        "log1p": np.log1p,
        "tanh": np.tanh,
        "sigmoid": lambda v: 1.0 / (1.0 + np.exp(-v)),
        "softplus": lambda v: np.logaddexp(v, 0.0),
    }[name](xl)


def _smooth_args(name, dtype, rng):
    """Random arguments over the operating range and far outside it (results that are normal numbers)."""
    wide = 700.0 if dtype == np.float64 else 85.0
    if name == "log1p":
        parts = [
            rng.uniform(-1.0, 1.0, 100_000),
            rng.uniform(0.0, 50.0, 100_000),
            10.0 ** rng.uniform(-30, 30, 100_000),
            -(10.0 ** rng.uniform(-30, -0.01, 100_000)),
        ]
    else:
        parts = [
            rng.uniform(-1.0, 1.0, 100_000),
            rng.uniform(-50.0, 50.0, 100_000),
            rng.uniform(-wide, wide, 100_000),
            np.geomspace(1e-30, 1e-3, 1000) * rng.choice([-1.0, 1.0], 1000),
        ]
    x = np.concatenate(parts).astype(dtype)
    ref = _reference(name, x)
    tiny = np.finfo(dtype).tiny
    keep = (np.abs(ref) > tiny) & (np.abs(ref) < np.finfo(dtype).max)
    return x[keep], ref[keep]


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("name, bound", [("exp", 1.5), ("expm1", 2.0), ("log1p", 4.0), ("softplus", 4.0)])
def test_smooth_kernels_are_within_a_few_ulps(name, bound, dtype):
    x, ref = _smooth_args(name, dtype, np.random.default_rng(11))
    got = np.asarray(jax.jit(getattr(fastmath, f"fast_{name}"))(jnp.asarray(x)))
    assert got.dtype == dtype
    spacing = np.spacing(np.abs(ref).astype(dtype)).astype(ref.dtype)
    ulps = np.asarray(np.abs(got.astype(ref.dtype) - ref) / spacing, dtype=np.float64)
    assert ulps.max() <= bound + _SLACK, (name, x[np.argmax(ulps)], ulps.max())


def test_smooth_kernels_special_values():
    inf, nan = np.inf, np.nan
    cases = {
        "exp": ([-inf, inf, nan, -800.0, 0.0], [0.0, inf, nan, 0.0, 1.0]),
        "expm1": ([-inf, inf, nan, -800.0, 0.0, -0.0, 1e-300], [-1.0, inf, nan, -1.0, 0.0, -0.0, 1e-300]),
        "log1p": (
            [-1.0, -2.0, inf, nan, 0.0, -0.0, 1e-300, 1e300],
            [-inf, nan, inf, nan, 0.0, -0.0, 1e-300, np.log(1e300)],
        ),
        "softplus": ([inf, -inf, nan, 800.0, -800.0, 0.0], [inf, 0.0, nan, 800.0, 0.0, np.log(2.0)]),
    }
    for name, (x, want) in cases.items():
        got = np.asarray(jax.jit(getattr(fastmath, f"fast_{name}"))(jnp.asarray(x, dtype=jnp.float64)))
        np.testing.assert_allclose(got, want, rtol=1e-15, atol=0, err_msg=name)
        zero = np.asarray(want) == 0
        assert np.array_equal(np.signbit(got[zero]), np.signbit(np.asarray(want)[zero])), name


@pytest.mark.parametrize("dtype, tanh_ulps, sigmoid_eps", [(np.float64, 7.0, 2.5), (np.float32, 4.5, 1.5)])
def test_tanh_and_sigmoid_accuracy(dtype, tanh_ulps, sigmoid_eps):
    """tanh is XLA's (its own accuracy, measured here); sigmoid = (1 + tanh(z/2))/2 is exact in absolute terms."""
    rng = np.random.default_rng(5)
    x = np.concatenate(
        [rng.uniform(-1, 1, 100_000), rng.uniform(-50, 50, 100_000), np.geomspace(1e-30, 1e-3, 1000)]
    ).astype(dtype)
    ref = _reference("tanh", x)
    got = np.asarray(jax.jit(fastmath.tanh)(jnp.asarray(x)))
    spacing = np.spacing(np.abs(ref).astype(dtype)).astype(ref.dtype)
    assert float(np.max(np.abs(got.astype(ref.dtype) - ref) / spacing)) <= tanh_ulps + _SLACK
    got = np.asarray(jax.jit(fastmath.sigmoid)(jnp.asarray(x)))
    assert got.dtype == dtype
    assert float(np.max(np.abs(got.astype(ref.dtype) - _reference("sigmoid", x)))) <= sigmoid_eps * np.finfo(dtype).eps
    special = np.asarray(fastmath.sigmoid(jnp.array([np.inf, -np.inf, np.nan, 0.0])))
    np.testing.assert_array_equal(special, [1.0, 0.0, np.nan, 0.5])


def test_smooth_kernel_derivatives_pass_check_grads_and_stay_positive():
    x = jnp.linspace(-6.0, 6.0, 37)
    for fn in (fastmath.fast_exp, fastmath.fast_expm1, fastmath.fast_softplus, fastmath.tanh, fastmath.sigmoid):
        check_grads(jax.jit(lambda t: jnp.sum(fn(t) * jnp.cos(t))), (x,), order=2, modes=("fwd", "rev"))
    check_grads(
        jax.jit(lambda q: jnp.sum(fastmath.fast_log1p(q) ** 2)),
        (jnp.linspace(-0.9, 5.0, 31),),
        order=2,
        modes=("fwd", "rev"),
    )
    # Far outside, the slopes are small positive numbers (JAX's 1 - tanh² and σ(1 - σ) round to 0 there).
    for name, z in (("tanh", 30.0), ("sigmoid", 40.0), ("sigmoid", -40.0)):
        slope = float(jax.grad(getattr(fastmath, name))(z))
        if name == "tanh":
            exact = 4 * np.exp(-2 * 30.0) / (1 + np.exp(-2 * 30.0)) ** 2
        else:
            exact = np.exp(-40.0) / (1 + np.exp(-40.0)) ** 2
        assert slope > 0 and slope == pytest.approx(exact, rel=1e-13)


def test_softplus_saturation_fast_form_equals_the_reference():
    from pendjax.actuators import _saturate_softplus_reference, saturate_softplus

    u = jnp.concatenate([jnp.linspace(-5.0, 5.0, 20001), jnp.array([0.0, -0.0, 0.45, -0.45, 1e-12, 1e3])])
    # The sharpness is traced: one compiled program per form serves every value.
    values = {f: jax.jit(f) for f in (saturate_softplus, _saturate_softplus_reference)}
    grads = {
        f: jax.jit(jax.vmap(jax.grad(f, argnums=(0, 1, 2)), in_axes=(0, None, None)))
        for f in (saturate_softplus, _saturate_softplus_reference)
    }
    fast32 = jax.jit(saturate_softplus)
    for sharpness in (1.0, 20.0, 200.0, 2000.0):
        fast = values[saturate_softplus](u, 0.45, sharpness)
        ref = values[_saturate_softplus_reference](u, 0.45, sharpness)
        assert np.all(np.isfinite(np.asarray(fast)))
        np.testing.assert_allclose(fast, ref, rtol=0, atol=4e-16)
        # derivatives with respect to u, u_max and the sharpness
        for g_fast, g_ref in zip(
            grads[saturate_softplus](u[:20001:97], 0.45, sharpness),
            grads[_saturate_softplus_reference](u[:20001:97], 0.45, sharpness),
        ):
            np.testing.assert_allclose(g_fast, g_ref, rtol=1e-9, atol=1e-12)
        # float32, also with sharpnesses whose e^{-k} underflows there (the reference then rounds too)
        got = fast32(u.astype(jnp.float32), jnp.float32(0.45), jnp.float32(sharpness))
        assert got.dtype == jnp.float32 and np.all(np.isfinite(np.asarray(got)))
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-7 if sharpness < 100 else 0.45 * np.log(2.0) / sharpness)


def test_softplus_saturation_check_grads_in_every_argument():
    from pendjax.actuators import saturate_softplus

    # u = ±1.3 hits the limit exactly (where |r - u_max| has its kink); sharpness 3 keeps the finite
    # differences' truncation error below check_grads' tolerance (at 20 it is not, for either form).
    u = jnp.linspace(-1.5, 1.5, 31)
    loss = jax.jit(lambda v, m, k: jnp.sum(saturate_softplus(v, m, k) ** 2))
    check_grads(loss, (u, 1.3, 3.0), order=2, modes=("fwd", "rev"))
    check_grads(loss, (u, 0.45, 4.0), order=1, modes=("fwd", "rev"))


def test_rollouts_with_fast_and_reference_surrogates_agree():
    """Smooth LQR (softplus limit) near upright, and the smooth swing-up hybrid (tanh signs, sigmoid blends,
    softplus limits) from hanging: whole trajectories with the fast kernels and with JAX's functions."""
    from pendjax.tune import LQRFamily, SwingUpFamily

    plant = cartpole_000()
    near = jnp.array([[0.0, a, 0.0, 0.0] for a in np.linspace(-0.6, 0.6, 8)])
    hanging = jnp.array([[0.0, np.pi - a, 0.0, 0.0] for a in np.linspace(0.05, 0.3, 4)])
    cases = [
        (LQRFamily(plant, limit=pj.SoftplusClip(0.45)), near, 2.0, 1e-11),
        (SwingUpFamily(plant, limit=pj.SoftplusClip(0.45)), hanging, 1.0, 1e-8),
    ]
    for family, x0, duration, tol in cases:
        runs = {}
        for enabled in (True, False):
            with fastmath.fast_smooth(enabled):
                ctrl = family.build(family.init(), smooth=True)
                runs[enabled] = pj.simulate_batch(plant, ctrl, x0, duration=duration).xs
        scale = np.max(np.abs(np.asarray(runs[False])), axis=-2, keepdims=True)
        assert np.max(np.abs(np.asarray(runs[True]) - np.asarray(runs[False])) / scale) < tol, type(family).__name__
        assert not np.array_equal(np.asarray(runs[True]), np.asarray(runs[False]))  # the switch did switch
    with pytest.raises(ValueError, match="enabled must be True or False"):
        fastmath.set_fast_smooth(1)
    assert fastmath.switches() == (True, True)
