"""Hybrid families: smooth and hard forms agree as the sharpness grows; the 004 gains equal python-control's."""

import control
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import pendjax as pj
from pendjax.actuators import Smooth, SoftplusClip
from pendjax.tune import BangBangPump, EnergyPump, LQRStabilizer, SwingUpFamily, WheelSwingUpFamily


def _states(n=400, seed=0):
    rng = np.random.default_rng(seed)
    return jnp.asarray(
        np.column_stack(
            [rng.uniform(-0.3, 0.3, n), rng.uniform(-np.pi, np.pi, n), rng.uniform(-1, 1, n), rng.uniform(-8, 8, n)]
        )
    )


@pytest.mark.parametrize("pump", [EnergyPump(), BangBangPump()], ids=["energy", "bangbang"])
def test_swing_up_family_smooth_converges_to_hard_with_the_sharpness(pump):
    plant = pj.preset("000")
    xs = _states()
    errors = []
    for sharpness in (20.0, 200.0, 2000.0, 20000.0):
        fam = SwingUpFamily(plant, SoftplusClip(0.45, sharpness), pump=pump, smoothing=Smooth(sharpness))
        p = fam.init()
        hard, smooth = fam.build(p, False), fam.build(p, True)
        u_h = jax.vmap(lambda x: hard.output(0.0, x, ()))(xs)
        u_s = jax.vmap(lambda x: smooth.output(0.0, x, ()))(xs)
        errors.append(float(jnp.mean(jnp.abs(u_h - u_s))))
    # The mean is carried by the states near a switch (capture, coast, sign): it shrinks like 1/sharpness.
    assert all(b < 0.5 * a for a, b in zip(errors, errors[1:])), errors
    assert errors[-1] < 1e-3 * 0.45
    # And whole rollouts: 1 s from hanging with a kick, smooth at 2e4 against hard.
    fam = SwingUpFamily(plant, SoftplusClip(0.45, 20000.0), pump=pump, smoothing=Smooth(20000.0))
    p = fam.init()
    x0 = jnp.array([[0.0, np.pi - 0.1, 0.0, 0.5], [0.0, np.pi + 0.05, 0.0, -0.3]])
    a = pj.simulate_batch(plant, fam.build(p, False), x0, duration=1.0)
    b = pj.simulate_batch(plant, fam.build(p, True), x0, duration=1.0)
    np.testing.assert_allclose(np.asarray(b.xs[..., 1]), np.asarray(a.xs[..., 1]), atol=2e-2)


def test_swing_up_family_parameters_round_trip_and_are_checked():
    plant = pj.preset("003")
    fam = SwingUpFamily(plant, SoftplusClip(1.0))
    p = fam.init(k=80.0, n=0.6, k_x=1.5, k_v=2.5, capture_angle=0.4, E_coast=-0.1, poles=(-3.0, -4.0, -5.0, -6.0))
    phys = fam.physical(p)
    for key, v in dict(k=80.0, n=0.6, k_x=1.5, k_v=2.5, E_coast_mgl=-0.1).items():
        assert phys[key] == pytest.approx(v, rel=1e-12)
    assert phys["capture_angle_deg"] == pytest.approx(np.rad2deg(0.4), rel=1e-12)
    np.testing.assert_allclose(sorted(phys["poles"]), [-6.0, -5.0, -4.0, -3.0], rtol=1e-12)
    A, B = (np.asarray(m) for m in pj.linearize(plant))
    np.testing.assert_allclose(phys["K"], np.asarray(control.acker(A, B, [-3.0, -4.0, -5.0, -6.0])).ravel(), rtol=1e-8)
    lqr_fam = SwingUpFamily(plant, SoftplusClip(1.0), stabilizer=LQRStabilizer())
    K = np.asarray(lqr_fam.gain(lqr_fam.init(Q_diag=(1.0, 50.0, 1.0, 1.0))))
    np.testing.assert_allclose(
        K, np.asarray(control.lqr(A, B, np.diag([1.0, 50.0, 1.0, 1.0]), np.eye(1))[0]), rtol=1e-8
    )
    with pytest.raises(ValueError, match="capture_angle"):
        fam.init(capture_angle=2.0)
    with pytest.raises(ValueError, match="cart-pole"):
        SwingUpFamily(pj.preset("004"), SoftplusClip(50.0))
    with pytest.raises(ValueError, match="pump"):
        SwingUpFamily(plant, SoftplusClip(1.0), pump="rockets")


def test_wheel_swing_up_family_gains_equal_python_control_and_the_document_switch():
    wheel = pj.preset("004")
    fam = WheelSwingUpFamily(wheel, SoftplusClip(50.0))
    p = fam.init()
    K_up, K_down = (np.asarray(k) for k in fam.gains(p))
    A, B = (np.asarray(m) for m in pj.linearize(wheel))
    Ad, Bd = (np.asarray(m) for m in pj.linearize(wheel, wheel.hanging()))
    up = [-3.9, -0.05, -3.9 + 8.65j, -3.9 - 8.65j]
    down = [5.0, 0.0, 5.0 + 8.65j, 5.0 - 8.65j]
    np.testing.assert_allclose(K_up.ravel(), np.real(np.asarray(control.acker(A, B, up))).ravel(), rtol=1e-8)
    np.testing.assert_allclose(
        K_down.ravel(), np.real(np.asarray(control.acker(Ad, Bd, down))).ravel(), rtol=1e-8, atol=1e-12
    )
    # The family's hard controller is the document's switch with those gains and the limit.
    reference = pj.controllers.UpDownSwitch(
        K_up=jnp.asarray(np.real(control.acker(A, B, up)))[None],
        K_down=jnp.asarray(np.real(control.acker(Ad, Bd, down)))[None],
        model=wheel,
        saturation=pj.Clip(50.0),
    )
    x0 = jnp.array([[np.pi - 0.05, 0.0, 0.3, 0.0], [0.4, 0.0, 0.0, 0.0]])
    a = pj.simulate_batch(wheel, fam.build(p, False), x0, duration=3.0, save_every=10)
    b = pj.simulate_batch(wheel, reference, x0, duration=3.0, save_every=10)
    np.testing.assert_allclose(np.asarray(a.xs), np.asarray(b.xs), rtol=1e-7, atol=1e-9)
    assert fam.physical(p)["switch_angle_deg"] == pytest.approx(90.0)
