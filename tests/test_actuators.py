import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pendjax import actuators as act
from pendjax.actuators import Clip, PolynomialClip, Saturation, SoftplusClip

U_MAX = 0.45
GRID = jnp.linspace(-3 * U_MAX, 3 * U_MAX, 2001)


def test_hard_saturation_is_clip():
    np.testing.assert_array_equal(act.saturate(GRID, U_MAX), np.clip(np.asarray(GRID), -U_MAX, U_MAX))


def test_tanh_with_sharpness_one_is_the_classical_law():
    np.testing.assert_allclose(
        act.saturate_tanh(GRID, U_MAX, 1.0), U_MAX * np.tanh(np.asarray(GRID) / U_MAX), rtol=1e-12, atol=1e-15
    )


@pytest.mark.parametrize(
    "fn", [act.saturate_tanh, act.saturate_softplus, act.saturate_algebraic, act.saturate_polynomial]
)
def test_smooth_saturations_converge_to_the_hard_one(fn):
    hard = np.clip(np.asarray(GRID), -U_MAX, U_MAX)
    errors = [float(np.max(np.abs(fn(GRID, U_MAX, k) - hard))) for k in (2.0, 8.0, 32.0, 128.0, 512.0)]
    assert all(b < a for a, b in zip(errors, errors[1:]))
    assert errors[-1] < 1e-3 * U_MAX
    # The stated bounds at the corner.
    assert float(act.saturate_softplus(U_MAX, U_MAX, 50.0)) == pytest.approx(U_MAX - np.log(2) * U_MAX / 50, rel=1e-9)
    assert float(act.saturate_tanh(U_MAX, U_MAX, 50.0)) == pytest.approx(
        U_MAX - U_MAX / 50 * (1 - np.tanh(1.0)), rel=1e-12
    )
    # Exactly linear inside the core.
    core = jnp.linspace(-U_MAX * 0.97, U_MAX * 0.97, 101)
    np.testing.assert_array_equal(act.saturate_tanh(core, U_MAX, 50.0), core)


@pytest.mark.parametrize("fn", [act.saturate_tanh, act.saturate_softplus, act.saturate_algebraic])
@pytest.mark.parametrize("sharpness", [1.0, 10.0, 100.0])
def test_smooth_saturations_have_nonzero_gradient_across_the_range(fn, sharpness):
    grad = jax.vmap(jax.grad(lambda u: fn(u, U_MAX, sharpness)))(GRID)
    assert np.all(np.isfinite(grad))
    assert np.all(grad > 0)
    w = 2 * np.log(2) * U_MAX / sharpness
    slope0 = {
        act.saturate_tanh: 1.0,
        act.saturate_softplus: 1.0 - 2.0 / (1.0 + np.exp(sharpness)),
        act.saturate_algebraic: U_MAX / np.sqrt(U_MAX**2 + w**2),
    }[fn]
    assert float(jax.grad(lambda u: fn(u, U_MAX, sharpness))(0.0)) == pytest.approx(slope0, rel=1e-9)
    assert np.all(np.asarray(fn(GRID, U_MAX, sharpness)) <= U_MAX + 1e-15)


@pytest.mark.parametrize(
    "fn", [act.saturate_tanh, act.saturate_softplus, act.saturate_algebraic, act.saturate_polynomial]
)
def test_smooth_saturations_are_finite_far_outside(fn):
    u = jnp.array([-1e12, -1e6, 1e6, 1e12])
    out = fn(u, U_MAX, 200.0)
    np.testing.assert_allclose(out, np.sign(u) * U_MAX, rtol=1e-2)
    assert np.all(np.isfinite(jax.vmap(jax.grad(lambda v: fn(v, U_MAX, 200.0)))(u)))


def test_algebraic_saturation_against_its_closed_form_and_check_grads():
    """u - s(u - u_max) + s(-u_max - u), s(z) = (z + sqrt(z² + w²))/2, in extended precision where it does not
    cancel; the corner gap equals the softplus clip's at the same sharpness; odd; second derivatives."""
    from jax.test_util import check_grads

    L = np.longdouble
    u = np.linspace(-3.0, 3.0, 6001)
    for sharpness in (2.0, 20.0, 200.0):
        w = L(2) * np.log(L(2)) * L(U_MAX) / L(sharpness)
        ul = u.astype(L)
        s = lambda z: (z + np.sqrt(z * z + w * w)) / 2  # noqa: E731
        ref = ul - s(ul - L(U_MAX)) + s(-L(U_MAX) - ul)
        got = np.asarray(act.saturate_algebraic(jnp.asarray(u), U_MAX, sharpness)).astype(L)
        assert float(np.max(np.abs(got - ref))) < 4e-16 * U_MAX
        # The corner gap: s(0) - s(-2 u_max) = w/2 - O(w²/u_max), i.e. log(2) u_max/sharpness to first order.
        corner = float(act.saturate_algebraic(U_MAX, U_MAX, sharpness))
        w64 = float(w)
        exact_gap = w64 / 2 - w64**2 / (2 * (np.sqrt(4 * U_MAX**2 + w64**2) + 2 * U_MAX))
        assert U_MAX - corner == pytest.approx(exact_gap, rel=1e-12)
        assert U_MAX - corner == pytest.approx(np.log(2) * U_MAX / sharpness, rel=0.4 / sharpness)
    np.testing.assert_array_equal(
        act.saturate_algebraic(-GRID, U_MAX, 20.0), -act.saturate_algebraic(GRID, U_MAX, 20.0)
    )
    tiny = act.saturate_algebraic(jnp.array([1e-300, -1e-200]), U_MAX, 20.0)  # relative accuracy down to 0
    w = 2 * np.log(2) * U_MAX / 20.0
    np.testing.assert_allclose(tiny, np.array([1e-300, -1e-200]) * U_MAX / np.sqrt(U_MAX**2 + w**2), rtol=1e-14)
    check_grads(
        jax.jit(lambda v, m, k: jnp.sum(act.saturate_algebraic(v, m, k) ** 2)),
        (jnp.linspace(-1.5, 1.5, 31), 1.3, 3.0),
        order=2,
        modes=("fwd", "rev"),
    )


def test_gradient_of_tanh_saturation_matches_finite_differences():
    def f(u):
        return act.saturate_tanh(u, U_MAX, 7.0)

    for u in (-1.0, -0.3, 1e-4, 0.2, 0.449, 0.9):
        h = 1e-6
        fd = (f(u + h) - f(u - h)) / (2 * h)
        assert float(jax.grad(f)(u)) == pytest.approx(float(fd), rel=1e-6, abs=1e-9)


def test_smooth_sign_and_step_converge():
    z = jnp.array([-1.0, -0.1, 0.1, 1.0])
    np.testing.assert_allclose(act.smooth_sign(z, 1e3), np.sign(z), atol=1e-12)
    np.testing.assert_allclose(act.smooth_step(z, 1e3), act.step(z), atol=1e-12)
    assert float(jax.grad(lambda v: act.smooth_sign(v, 5.0))(0.0)) == pytest.approx(5.0)
    assert float(act.blend(0.25, 4.0, 8.0)) == pytest.approx(7.0)


def test_saturation_object():
    s = Clip(U_MAX)
    assert isinstance(s, Saturation)
    assert float(s(1.0)) == U_MAX
    assert float(SoftplusClip(U_MAX, 1e4)(1.0)) == pytest.approx(U_MAX, rel=1e-4)
    assert SoftplusClip(U_MAX).hard() == s
    # Kind "none" is gone (no limit is None); an unknown word is refused by the parser, naming the kinds.
    with pytest.raises(ValueError, match="kind"):
        act.saturation("none", U_MAX)
    with pytest.raises(ValueError, match="kind"):
        act.saturation("cubic", U_MAX)
    with pytest.raises(ValueError, match=r"Clip\.u_max"):
        Clip(-1.0).check()


def test_polynomial_saturation_pieces_corner_gap_smoothness_and_check_grads():
    """Linear up to u_max - h, the limit from u_max + h, the smoothstep slope between (an independent longdouble
    evaluation of the stated formula), the softplus clip's corner gap, odd, C² at the knots, second derivatives."""
    from jax.test_util import check_grads

    L = np.longdouble
    u = np.linspace(-3.0, 3.0, 6001)
    for sharpness in (4.0, 20.0, 200.0):
        h = 16 * np.log(2.0) / 3 * U_MAX / sharpness
        got = np.asarray(act.saturate_polynomial(jnp.asarray(u), U_MAX, sharpness))
        r = np.abs(u).astype(L)
        t = np.clip((r - L(U_MAX) + L(h)) / (2 * L(h)), 0, 1)
        ref = np.sign(u) * (np.minimum(r, L(U_MAX) + L(h)) - 2 * L(h) * (t**3 - t**4 / 2))
        assert float(np.max(np.abs(got.astype(L) - ref))) < 4e-16
        inside, outside = np.abs(u) <= U_MAX - h, np.abs(u) >= U_MAX + h
        np.testing.assert_array_equal(got[inside], u[inside])
        np.testing.assert_array_equal(got[outside], np.sign(u[outside]) * U_MAX)
        # The softplus clip's stated gap (its own is that up to e^{-2 sharpness}).
        assert U_MAX - float(act.saturate_polynomial(U_MAX, U_MAX, sharpness)) == pytest.approx(
            np.log(2) * U_MAX / sharpness, rel=1e-12
        )
        slope = jax.vmap(jax.grad(lambda v: act.saturate_polynomial(v, U_MAX, sharpness)))(jnp.asarray(u))
        assert np.all((np.asarray(slope) >= 0) & (np.asarray(slope) <= 1))
        # C²: slope and curvature continuous at the knots (one-sided values 1e-9 apart agree), third derivative not.
        d1 = jax.grad(lambda v: act.saturate_polynomial(v, U_MAX, sharpness))
        d2 = jax.grad(d1)
        for knot in (U_MAX - h, U_MAX + h):
            for d in (d1, d2):
                assert abs(float(d(knot - 1e-9)) - float(d(knot + 1e-9))) < 1e-6 / h
            assert float(jax.grad(d2)(U_MAX - h + 1e-9)) == pytest.approx(-6 / (2 * h) ** 2 * 2 * h / 2 / h, rel=1e-6)
    np.testing.assert_array_equal(
        act.saturate_polynomial(-GRID, U_MAX, 20.0), -act.saturate_polynomial(GRID, U_MAX, 20.0)
    )
    assert float(jax.grad(lambda v: act.saturate_polynomial(v, U_MAX, 20.0))(0.0)) == 1.0
    # Below the smallest sharpness h would exceed u_max: it is clamped, the function stays odd with slope 1 at 0.
    small = act.saturate_polynomial(jnp.array([0.0, 1e-3, -1e-3]), U_MAX, 1.0)
    assert float(small[0]) == 0.0 and float(small[1]) == -float(small[2]) == pytest.approx(1e-3, rel=1e-5)
    assert float(jax.grad(lambda v: act.saturate_polynomial(v, U_MAX, 1.0))(0.0)) == 1.0
    # A small step: the third derivative is large (~1/h²) and jumps at the knots, which the default step feels.
    check_grads(
        jax.jit(lambda v, m, k: jnp.sum(act.saturate_polynomial(v, m, k) ** 2)),
        (jnp.linspace(-1.5, 1.5, 31), 1.3, 30.0),
        order=2,
        modes=("fwd", "rev"),
        eps=1e-6,
    )
    assert PolynomialClip(U_MAX, 20.0)(0.4) == act.saturate_polynomial(0.4, U_MAX, 20.0)


# ------------------------------------------------------------------ options as objects


def test_saturation_parses_every_name_into_its_object_and_refuses_others_naming_the_kinds():
    assert act.saturation("polynomial", 0.45, 10) == PolynomialClip(0.45, 10)
    assert act.saturation("softplus", 0.45) == SoftplusClip(0.45) == SoftplusClip(0.45, 20.0)
    assert act.saturation("hard", 0.45, 10) == Clip(0.45)
    assert set(act.SATURATIONS) == {"hard", "tanh", "softplus", "algebraic", "polynomial"}
    for name, cls in act.SATURATIONS.items():
        limit = act.saturation(name, 0.45, 7.0)
        assert type(limit) is cls and isinstance(limit, Saturation) and limit.u_max == 0.45
        assert limit.hard() == Clip(0.45)
        if cls is not Clip:
            assert limit.sharpness == 7.0 and limit.is_smooth
    with pytest.raises(
        ValueError, match=r"kind must be one of \('hard', 'tanh', 'softplus', 'algebraic', 'polynomial'\)"
    ):
        act.saturation("bogus", 1)
    with pytest.raises(ValueError, match="bogus"):
        act.saturation("bogus", 1)


def test_each_limit_object_applies_its_own_function():
    u = jnp.linspace(-2.0, 2.0, 41)
    np.testing.assert_array_equal(Clip(U_MAX)(u), act.saturate(u, U_MAX))
    for cls, fn in (
        (act.TanhClip, act.saturate_tanh),
        (SoftplusClip, act.saturate_softplus),
        (act.AlgebraicClip, act.saturate_algebraic),
        (PolynomialClip, act.saturate_polynomial),
    ):
        np.testing.assert_array_equal(cls(U_MAX, 7.0)(u), fn(u, U_MAX, 7.0))


def _surrogates():
    from pendjax.controllers import BoundaryLayer, SignSwitching, SmoothSignSwitching, TanhLayer

    smooth = {
        "softplus": SoftplusClip(0.45, 30.0),
        "tanh": act.TanhClip(0.5, 3.0),
        "algebraic": act.AlgebraicClip(0.6, 4.0),
        "polynomial": PolynomialClip(0.7, 5.0),
        "smooth": act.Smooth(40.0),
        "layer": TanhLayer(),
        "sign": SmoothSignSwitching(60.0),
    }
    hard = {
        "softplus": Clip(0.45),
        "tanh": Clip(0.5),
        "algebraic": Clip(0.6),
        "polynomial": Clip(0.7),
        "smooth": act.Hard(),
        "layer": BoundaryLayer(),
        "sign": SignSwitching(),
    }
    return smooth, hard


def test_harden_maps_each_smooth_object_to_its_hard_one_and_leaves_hard_ones_as_they_are():
    smooth, hard = _surrogates()
    assert act.harden(smooth) == hard
    assert act.harden(hard) == hard
    for name in smooth:
        assert act.harden(smooth[name]) == hard[name], name
        assert smooth[name].is_smooth and not hard[name].is_smooth, name
    # Inside other containers and beside arrays (which are kept as they are).
    K = jnp.arange(4.0)
    out = act.harden([(K, smooth["softplus"]), {"inner": [smooth["smooth"], None]}])
    assert out[0][0] is K and out[0][1] == Clip(0.45) and out[1] == {"inner": [act.Hard(), None]}


def _outputs(controller, states):
    return jax.vmap(lambda x: controller.output(0.0, x, ()))(states)


@pytest.mark.parametrize("name", ["hybrid_000", "energy_swing_up_003", "smc_002", "swing_up_004"])
def test_harden_of_a_smooth_preset_is_the_hard_preset_with_its_outputs(name):
    """A nested controller (a supervisor with a stabiliser, a pump, its limit) hardened is exactly the hard law."""
    from pendjax.controllers import TanhLayer, presets

    smooth, hard = {
        "hybrid_000": lambda: (presets.hybrid_000(smooth=True), presets.hybrid_000()),
        "energy_swing_up_003": lambda: (presets.energy_swing_up_003(smooth=True), presets.energy_swing_up_003()),
        "smc_002": lambda: (presets.smc_002(switching=TanhLayer()), presets.smc_002()),
        "swing_up_004": lambda: (presets.swing_up_004().replace(smoothing=act.Smooth(20.0)), presets.swing_up_004()),
    }[name]()
    hardened = act.harden(smooth)
    assert jax.tree.structure(hardened) == jax.tree.structure(hard)
    for a, b in zip(jax.tree.leaves(hardened), jax.tree.leaves(hard), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    rng = np.random.default_rng(3)
    states = jnp.asarray(rng.normal(size=(64, 4)) * [0.3, 2.0, 1.0, 3.0])
    u_hard, u_hardened, u_smooth = (_outputs(c, states) for c in (hard, hardened, smooth))
    np.testing.assert_array_equal(np.asarray(u_hardened), np.asarray(u_hard))
    assert not np.array_equal(np.asarray(u_smooth), np.asarray(u_hard))  # the smooth law did differ


def test_with_sharpness_changes_every_smooth_object_and_leaves_the_hard_ones():
    from pendjax.controllers import BangBang, BoundaryLayer, SmoothSignSwitching, TanhLayer, presets

    tree = {
        "limit": SoftplusClip(0.45, 20.0),
        "poly": PolynomialClip(1.0, 5.0),
        "law": BangBang(0.45, smoothing=act.Smooth(20.0)),
        "switch": SmoothSignSwitching(50.0),
        "clip": Clip(0.45),
        "hard": act.Hard(),
        "layer": BoundaryLayer(),
    }
    out = act.with_sharpness(tree, 7.0)
    assert out["limit"] == SoftplusClip(0.45, 7.0) and out["poly"] == PolynomialClip(1.0, 7.0)
    assert out["law"].smoothing == act.Smooth(7.0) and out["law"].u_max == 0.45
    assert out["switch"] == SmoothSignSwitching(7.0)
    assert (out["clip"], out["hard"], out["layer"]) == (Clip(0.45), act.Hard(), BoundaryLayer())
    assert act.sharpness_of(out) == 7.0
    assert act.sharpness_of({"a": Clip(1.0), "b": act.Hard()}) is None
    assert act.with_sharpness(act.harden(tree), 7.0) == act.harden(tree)
    # tanh(s/ε) has no sharpness of its own (its width is the law's ε): left as it is.
    assert act.with_sharpness(TanhLayer(), 7.0) == TanhLayer()
    # A nested preset: the switch (50) and the pump's sign (20) both at the new sharpness, the limit too.
    law = act.with_sharpness(presets.hybrid_000(smooth=True), 80.0)
    assert law.smoothing == act.Smooth(80.0) and law.swing_up.smoothing == act.Smooth(80.0)
    assert law.saturation == SoftplusClip(0.45, 80.0)
    # A traced sharpness (a schedule's) is a leaf like any other.
    assert float(jax.jit(lambda s: act.with_sharpness(tree, s)["limit"].sharpness)(3.0)) == 3.0


def test_limits_that_differ_only_in_values_share_one_compiled_program():
    import pendjax as pj

    f = jax.jit(lambda limit, u: limit(u))
    # A length no other test uses: JAX keeps compiled programs in memory by their HLO, so a program another
    # test already compiled would not count as new here.
    u = jnp.linspace(-1.0, 1.0, 37)
    f(SoftplusClip(0.45, 20.0), u)
    with pj.count_compiles() as log:
        got = f(SoftplusClip(0.6, 35.0), u)
    assert log.n == 0, log.names
    np.testing.assert_array_equal(got, act.saturate_softplus(u, 0.6, 35.0))
    with pj.count_compiles() as log:
        f(PolynomialClip(0.45, 20.0), u)  # another form is another program
    assert log.n == 1
