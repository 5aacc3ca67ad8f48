import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

import pendjax as pj
from pendjax import metrics
from pendjax.actuators import Smooth
from pendjax.controllers import (
    BangBang,
    BoundaryLayer,
    EnergySwingUp,
    FeedbackLinearization,
    PredictiveControl,
    SignSwitching,
    SlidingMode,
    SmoothSignSwitching,
    SpeedGradient,
    StateFeedback,
    TanhLayer,
    presets,
)
from pendjax.plants import (
    THETA,
    THETA_DOT,
    THETA_P,
    THETA_P_DOT,
    cartpole_000,
    cartpole_002,
    cartpole_003,
    reaction_wheel_004,
)
from pendjax.signals import SmoothStep, Step


def _upright(traj, angle=THETA, rate=THETA_DOT, tol_deg=1.0, window=500):
    return bool(
        metrics.upright_at_end(traj.xs, angle, rate, angle_tol=np.deg2rad(tol_deg), rate_tol=0.1, window=window)
    )


# ------------------------------------------------------------------ 000


@pytest.mark.parametrize("pole", [-5.0, -10.0, -15.0])
def test_000_stabilises_from_5_degrees(pole):
    traj = pj.simulate(
        cartpole_000(), presets.pole_placement_000(pole), jnp.array([0, np.deg2rad(5), 0, 0]), duration=4.0
    )
    assert _upright(traj)


def test_000_from_30_degrees_minus_1_fails_minus_10_and_12_succeed():
    x0 = jnp.array([0, np.deg2rad(30), 0, 0])
    ok = {
        p: _upright(pj.simulate(cartpole_000(), presets.pole_placement_000(p), x0, duration=5.0))
        for p in (-1.0, -10.0, -12.0)
    }
    assert ok == {-1.0: False, -10.0: True, -12.0: True}


def test_000_document_spread_poles_give_the_same_behaviour():
    x0 = jnp.array([0, np.deg2rad(30), 0, 0])
    a = pj.simulate(cartpole_000(), presets.pole_placement_000(-10.0, spread=True), x0, duration=3.0)
    b = pj.simulate(cartpole_000(), presets.pole_placement_000(-10.0), x0, duration=3.0)
    assert float(jnp.max(jnp.abs(a.xs - b.xs))) < 1e-2 and _upright(a, window=200)


def test_000_hybrid_from_hanging_with_a_push_records_what_happens():
    """From hanging (180°) with a 0.1 N push, bang-bang keeps pumping while the rod whirls past
    upright too fast for the 0.45 N stabiliser to catch it, as the document reports for its
    150° and 180°+push cases ("the pendulum could revolve very quickly ... rotate continuously")."""
    plant = cartpole_000()
    push = pj.Pulse(0.1, 0.0, 0.1)
    for pole in (-10.0, -12.0):
        traj = pj.simulate(plant, presets.hybrid_000(pole), plant.hanging(), duration=10.0, disturbance=push)
        assert bool(traj.is_finite())
        assert not _upright(traj)
        assert float(jnp.max(jnp.abs(traj.xs[:, THETA] - jnp.pi))) > 2 * np.pi  # full revolutions
        assert float(jnp.max(jnp.abs(traj.us))) <= presets.U_MAX_000 + 1e-12
    # The document also reports success from 90° (best at -15); in this model it fails there
    # too: 0.45 N is more than the 0.37 N weight of the rod, and the bang-bang law pumps the
    # rod past the upright's energy within one swing, so it arrives too fast to be caught.
    traj = pj.simulate(plant, presets.hybrid_000(-15.0), jnp.array([0.0, np.pi / 2, 0.0, 0.0]), duration=10.0)
    E = jax.vmap(plant.pendulum_energy)(traj.xs[:200])
    mgl = plant.m * plant.g * plant.l
    assert float(jnp.max(E)) > 2 * mgl  # from -mgl at 90° to above +2 mgl in 0.2 s
    assert not _upright(traj)


# ------------------------------------------------------------------ 002

DOC_002 = {"SMC eps=0.7": (0.0009469, 0.05336, 0.1986), "FL": (0.0004306, 0.03057, 0.1016)}


def _sampled(c):
    # A digital controller at 1 kHz: with it the sign law chatters as on hardware.
    return pj.Sampled(c, 1e-3)


def test_002_boundary_layer_cuts_chattering_and_lengthens_settling():
    plant = cartpole_002()
    x0 = jnp.array([0.0, 0.2 * np.pi, 0.0, 0.0])  # 36°
    runs = {
        sw: pj.simulate(plant, _sampled(presets.smc_002(switching=law)), x0, duration=10.0)
        for sw, law in (("sign", SignSwitching()), ("sat", BoundaryLayer()))
    }
    tv = {k: float(metrics.total_variation(t.us)) for k, t in runs.items()}
    settle = {k: float(metrics.settling_time(t.ts, t.xs[:, THETA], 0.01)) for k, t in runs.items()}
    assert tv["sign"] >= 10 * tv["sat"]
    assert settle["sat"] > settle["sign"]
    assert _upright(runs["sat"], window=2000)


def test_002_reference_tracking_table_beside_the_document(capsys):
    """The document ranks FL above SMC ε = 0.7 on all three indices. Its formulas, read
    literally (pendulum loops alone, e = θ - θ_r, no feedforward of the reference's rate),
    give the opposite here: FL's K1 = K2 = 20 leave an error pole at -1.05 s⁻¹ (s² + 20 s + 20),
    slower than the SMC's λ = 3 with boundary-layer gain K/ε ≈ 29, so FL lags the 2 s
    reference move more. The SMC's numbers land within 10× of the document's."""
    plant = cartpole_002()
    ref = SmoothStep(0.3, start=2.0, duration=2.0)
    # As the document: the pendulum loops alone, and no feedforward of the reference's
    # derivatives (its s = λ e + θ̇ and v = -K1 e - K2 θ̇).
    laws = {
        "SMC eps=0.7": presets.smc_002(reference=ref, cart_loop=False, feedforward=False),
        "FL": presets.fl_002(reference=ref, cart_loop=False, feedforward=False),
    }
    ours = {}
    for name, law in laws.items():
        traj = pj.simulate(plant, _sampled(law), jnp.zeros(4), duration=8.0)
        e = traj.xs[:, THETA] - jax.vmap(ref)(traj.ts)
        ours[name] = (float(metrics.ise(traj.ts, e)), float(metrics.iae(traj.ts, e)), float(metrics.itae(traj.ts, e)))
    with capsys.disabled():
        print("\n002 reference step to 0.3 rad at 2 s:      ISE          IAE        ITAE")
        for name in laws:
            print(f"  {name:<12} pendjax   {ours[name][0]:11.4g} {ours[name][1]:11.4g} {ours[name][2]:11.4g}")
            print(f"  {name:<12} document  {DOC_002[name][0]:11.4g} {DOC_002[name][1]:11.4g} {DOC_002[name][2]:11.4g}")
    assert all(f > s for f, s in zip(ours["FL"], ours["SMC eps=0.7"]))  # not the document's ranking
    for got, doc in zip(ours["SMC eps=0.7"], DOC_002["SMC eps=0.7"]):
        assert doc / 10 < got < 10 * doc
    # With the reference's derivatives fed forward both laws track almost exactly.
    for name, law in {
        "SMC": presets.smc_002(reference=ref, cart_loop=False),
        "FL": presets.fl_002(reference=ref, cart_loop=False),
    }.items():
        traj = pj.simulate(plant, _sampled(law), jnp.zeros(4), duration=8.0)
        e = traj.xs[:, THETA] - jax.vmap(ref)(traj.ts)
        assert float(metrics.ise(traj.ts, e)) < 1e-7, name


def test_002_fl_with_its_cart_loop_stabilises_all_four_states():
    traj = pj.simulate(cartpole_002(), presets.fl_002(), jnp.array([0.0, 0.2 * np.pi, 0.0, 0.0]), duration=25.0)
    assert float(jnp.max(jnp.abs(traj.final_state))) < 0.05


def test_002_smc_sign_law_holds_the_pendulum():
    traj = pj.simulate(
        cartpole_002(),
        _sampled(presets.smc_002(switching=SignSwitching())),
        jnp.array([0, 0.2 * np.pi, 0, 0]),
        duration=6.0,
    )
    assert float(jnp.max(jnp.abs(traj.xs[-1000:, THETA]))) < 0.02


# ------------------------------------------------------------------ 003


def _count_sign_changes(v):
    v = np.asarray(v)
    v = v[v != 0]
    return int(np.sum(np.sign(v[1:]) != np.sign(v[:-1])))


def test_003_energy_swing_up_from_rest_hanging_hands_over_and_holds():
    plant = cartpole_003()
    ctrl = presets.energy_swing_up_003()
    traj = pj.simulate(plant, ctrl, plant.hanging(), duration=20.0)
    E = np.asarray(jax.vmap(plant.pendulum_energy)(traj.xs))
    mode = np.asarray(jax.vmap(ctrl.mode)(traj.xs))
    scale = 2 * plant.m * plant.g * plant.l
    captured = int(np.argmax(mode == 2))
    assert mode[captured] == 2, "never reached the capture zone"
    assert abs(E[captured]) < 0.05 * scale  # |E - E0| < 5 % of 2 m g l at the handover
    assert np.all(mode[captured + 2000 :] == 2)  # stays with the stabiliser
    assert _upright(traj, window=2000)
    swings = _count_sign_changes(traj.xs[:captured, THETA_DOT])
    switches = _count_sign_changes(traj.us[:captured, 0])
    assert 1 <= swings < 40 and 1 <= switches < 200


def test_003_speed_gradient_law_raises_the_energy():
    plant = cartpole_003()
    law = SpeedGradient(model=plant, k=50.0, n=0.5)
    x0 = plant.hanging().at[THETA_DOT].set(0.5)
    traj = pj.simulate(plant, law, x0, duration=5.0)
    E = jax.vmap(plant.pendulum_energy)(traj.xs)
    assert float(E[-1]) > float(E[0]) + 0.5 * 2 * plant.m * plant.g * plant.l


def test_speed_gradient_smooth_mode_tends_to_the_hard_law():
    """smoothing=Smooth(k) (the softplus saturation) runs, and a sharp one gives the hard law's force away from the limit
    (it failed with an AttributeError: the law had no sharpness)."""
    plant = cartpole_003()
    x = plant.hanging().at[THETA_DOT].set(0.5)
    hard = SpeedGradient(model=plant, k=1.0, n=0.5)
    soft = SpeedGradient(model=plant, k=1.0, n=0.5, smoothing=Smooth(1e3))
    u_hard, u_soft = float(hard.output(0.0, x, ())[0]), float(soft.output(0.0, x, ())[0])
    a = hard.acceleration(0.0, x)
    assert 0 < abs(float(a)) < 0.5 * 0.5 * plant.g  # unsaturated: the smooth clip must agree here
    assert np.isfinite(u_soft) and abs(u_soft - u_hard) <= 1e-3 * abs(u_hard)


def test_003_predictive_control_sampling_period_honest_account():
    """The document: T0 = 0.05 s unstable, T0 = 0.01 s stable. On the model (30) with this
    unconstrained MPC, what decides is the horizon in time, N T0, against the pendulum's
    unstable time constant (0.18 s): at N = 10, T0 = 0.05 s (0.5 s) is stable and
    T0 = 0.01 s (0.1 s) is not; with N T0 = 0.5 s both are stable."""
    plant = cartpole_003()
    push = pj.Pulse(0.5, 0.5, 0.1)

    def holds(T0, N):
        traj = pj.simulate(
            plant,
            presets.predictive_003(period=T0, horizon=N, lam=0.1),
            jnp.array([0, 0.05, 0, 0.0]),
            duration=3.0,
            disturbance=push,
        )
        return bool(traj.is_finite()) and float(jnp.max(jnp.abs(traj.xs[:, THETA]))) < 0.2

    assert holds(0.05, 10) and not holds(0.01, 10)
    assert holds(0.01, 50)


def test_predictive_control_is_differentiable_in_lambda():
    plant = cartpole_003()

    def cost(lam):
        c = presets.predictive_003(period=0.01, horizon=20, lam=lam)
        traj = pj.simulate(plant, c, jnp.array([0, 0.05, 0, 0.0]), duration=0.5)
        return jnp.sum(traj.xs[:, THETA] ** 2)

    g = jax.grad(cost)(0.1)
    h = 1e-5
    assert float(g) == pytest.approx(float((cost(0.1 + h) - cost(0.1 - h)) / (2 * h)), rel=1e-5)


# ------------------------------------------------------------------ 004


def test_004_switching_controller_swings_up_from_hanging_and_holds():
    wheel = reaction_wheel_004()
    x0 = wheel.hanging().at[THETA_P].add(-0.05)  # at rest exactly hanging, u = 0: a nudge
    traj = pj.simulate(wheel, presets.swing_up_004(), x0, duration=10.0)
    assert _upright(traj, THETA_P, THETA_P_DOT)
    # With the stable down controller it just settles hanging.
    traj = pj.simulate(wheel, presets.switching_004(), x0, duration=10.0)
    assert float(jnp.abs(metrics.wrap_angle(traj.final_state[THETA_P] - jnp.pi))) < 0.01


@pytest.mark.parametrize("decoupled", [False, True])
def test_004_observer_loop_converges_from_a_wrong_estimate(decoupled):
    wheel = reaction_wheel_004(viscous=0.0, coulomb=0.0)
    ctrl = presets.observer_feedback_004(decoupled=decoupled, x_hat0=jnp.array([0.05, 0.0, 0.0, 0.0]))
    x0 = jnp.array([0.1, 0.0, 0.0, 0.0])
    traj = pj.simulate(wheel, ctrl, x0, duration=5.0)
    assert _upright(traj, THETA_P, THETA_P_DOT)
    # u = -K x̂ has come to -K x: the estimate converged (along K).
    u_true = -(jnp.atleast_2d(ctrl.K) @ traj.xs[-2])[0]
    assert float(jnp.abs(traj.us[-1, 0] - u_true)) < 1e-3


def test_004_observers_with_bearing_friction():
    """With the real (unmodelled) bearing friction the decoupled observers still hold the
    pendulum; the full design's larger cross gains let the wheel run away (the document, too,
    found its observer less effective on the rig)."""
    wheel = reaction_wheel_004()
    x0 = jnp.array([0.1, 0.0, 0.0, 0.0])
    dec = pj.simulate(wheel, presets.observer_feedback_004(decoupled=True), x0, duration=10.0)
    full = pj.simulate(wheel, presets.observer_feedback_004(decoupled=False), x0, duration=10.0)
    assert _upright(dec, THETA_P, THETA_P_DOT)
    assert float(jnp.abs(full.final_state[3])) > 100 * float(jnp.abs(dec.final_state[3]))


# ------------------------------------------------------------------ every controller: jit, vmap, grads


def _smooth_cases():
    p0, p2, p3, w = cartpole_000(), cartpole_002(), cartpole_003(), reaction_wheel_004(coulomb_sharpness=50.0)
    x_small = jnp.array([0.0, 0.2, 0.0, 0.0])
    return {
        "state_feedback": (
            p0,
            presets.pole_placement_000(-10.0).replace(saturation=pj.SoftplusClip(0.45, 20.0)),
            x_small,
            ("K",),
        ),
        "smc": (p2, presets.smc_002(switching=TanhLayer()), x_small, ("lam", "beta", "K_theta", "K_x", "eps")),
        "fl": (p2, presets.fl_002(), x_small, ("K1", "K2", "K3", "K4")),
        "bang_bang": (p0, BangBang(0.45, smoothing=Smooth(20.0)), jnp.array([0.0, 3.0, 0.0, 0.5]), ("u_max",)),
        "energy": (
            p3,
            EnergySwingUp(model=p3, smoothing=Smooth(20.0), k_x=1.0, k_v=1.0),
            jnp.array([0.0, 3.0, 0.0, 0.5]),
            ("k", "n", "k_x", "k_v"),
        ),
        "hybrid": (p0, presets.hybrid_000(-10.0, smooth=True), jnp.array([0.0, 0.6, 0.0, 0.0]), ("theta_s",)),
        "supervisor": (
            p3,
            presets.energy_swing_up_003(smooth=True),
            jnp.array([0.0, 2.5, 0.0, 1.0]),
            ("capture_angle",),
        ),
        "wheel_switch": (
            w,
            presets.swing_up_004().replace(smoothing=Smooth(20.0)),
            jnp.array([2.0, 0.0, 0.5, 0.0]),
            ("K_up",),
        ),
    }


@pytest.mark.parametrize("name", sorted(_smooth_cases()))
def test_controller_jits_vmaps_and_has_finite_difference_gradients(name):
    plant, ctrl, x0, fields = _smooth_cases()[name]
    n = 50

    def cost(params):
        c = ctrl.replace(**params)
        traj = pj.simulate(plant, c, x0, n_steps=n, dt=1e-3)
        return jnp.sum(traj.xs[:, 1] ** 2 + 0.1 * traj.xs[:, 0] ** 2) * 1e-3 + 1e-4 * jnp.sum(traj.us**2) * 1e-3

    params = {f: jnp.asarray(getattr(ctrl, f), dtype=float) for f in fields}
    jitted = jax.jit(cost)
    assert float(jitted(params)) == pytest.approx(float(cost(params)), rel=1e-12)
    check_grads(jitted, (params,), order=1, modes=["rev"], rtol=1e-4, atol=1e-8, eps=1e-6)
    # vmap over initial states and over a parameter.
    x0s = jnp.stack([x0, x0 * 0.9, x0 * 1.1])
    batch = pj.simulate_batch(plant, ctrl, x0s, n_steps=n)
    single = pj.simulate(plant, ctrl, x0s[2], n_steps=n)
    np.testing.assert_allclose(batch.xs[2], single.xs, rtol=1e-10, atol=1e-12)
    f0 = fields[0]
    stacked = pj.stack([ctrl.replace(**{f0: getattr(ctrl, f0) * s}) for s in (0.95, 1.05)])
    per_param = pj.simulate_batch(plant, stacked, x0, controller_axis=0, x0_axis=None, n_steps=n)
    loop = pj.simulate(plant, ctrl.replace(**{f0: getattr(ctrl, f0) * 1.05}), x0, n_steps=n)
    np.testing.assert_allclose(per_param.xs[1], loop.xs, rtol=1e-10, atol=1e-12)


def test_smooth_modes_converge_to_hard_modes():
    p0, p3 = cartpole_000(), cartpole_003()
    pairs = [
        (lambda k: BangBang(0.45, smoothing=Smooth(k)), BangBang(0.45), p0),
        (lambda k: EnergySwingUp(model=p3, smoothing=Smooth(k)), EnergySwingUp(model=p3), p3),
        (
            # The switch and the limit at k; the bang-bang pump's sign stays at its own sharpness (20).
            lambda k: presets.hybrid_000(-10.0, smooth=True).replace(
                smoothing=Smooth(k), saturation=pj.SoftplusClip(0.45, k)
            ),
            presets.hybrid_000(-10.0),
            p0,
        ),
        (
            lambda k: presets.smc_002(switching=SmoothSignSwitching(k)),
            presets.smc_002(switching=SignSwitching()),
            cartpole_002(),
        ),
    ]
    rng = np.random.default_rng(0)
    states = jnp.asarray(rng.normal(size=(200, 4)) * [0.1, 1.0, 0.5, 2.0])
    for make, hard, _plant in pairs:
        u_hard = jax.vmap(lambda x: hard.output(0.0, x, ()))(states)
        errs = []
        for k in (1e1, 1e3, 1e5):
            u = jax.vmap(lambda x: make(k).output(0.0, x, ()))(states)
            errs.append(float(jnp.median(jnp.abs(u - u_hard))))
        assert errs[2] < errs[0] and errs[2] < 1e-3 * (1 + float(jnp.median(jnp.abs(u_hard))))


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: SlidingMode(model=cartpole_002(), eps=0.0), r"SlidingMode\.eps"),
        (lambda: SlidingMode(model=cartpole_002(), lam=-1.0), r"SlidingMode\.lam"),
        (lambda: SlidingMode(model=cartpole_002(), switching="sgn"), "switching"),
        (lambda: BangBang(-0.45), r"BangBang\.u_max"),
        (lambda: EnergySwingUp(model=cartpole_003(), n=-1.0), r"EnergySwingUp\.n"),
        (lambda: FeedbackLinearization(model=cartpole_002(), K1=0.0), r"FeedbackLinearization\.K1"),
        (lambda: PredictiveControl(model=cartpole_003(), horizon=0), "horizon"),
        (lambda: PredictiveControl(model=cartpole_003(), lam=-0.1), r"PredictiveControl\.lam"),
        (lambda: StateFeedback(K=jnp.zeros((1, 4)), saturation=pj.Clip(-1.0)), r"Clip\.u_max"),
        (lambda: SlidingMode(model=cartpole_002().replace(m=-2.0)), r"CartPole\.m"),
    ],
)
def test_bad_controller_parameters_raise(make, match):
    with pytest.raises(ValueError, match=match):
        c = make()
        c.check()


def test_simulate_checks_the_controller():
    with pytest.raises(ValueError, match=r"SlidingMode\.eps"):
        pj.simulate(cartpole_002(), SlidingMode(model=cartpole_002(), eps=-0.1), jnp.zeros(4), duration=0.1)
    with pytest.raises(ValueError, match=r"StateFeedback does not fit CartPole \(state of shape \(4,\)\)"):
        pj.simulate(cartpole_002(), StateFeedback(K=jnp.zeros((1, 3))), jnp.zeros(4), duration=0.1)


def test_state_feedback_follows_a_step_reference():
    plant = cartpole_002()
    A, B = pj.linearize(plant)
    from pendjax.design import lqr

    K = lqr(A, B, np.diag([10.0, 10.0, 1.0, 1.0]), np.eye(1)).K
    ref = Step(jnp.array([1.0, 0.0, 0.0, 0.0]), start=1.0, before=jnp.zeros(4))
    traj = pj.simulate(plant, StateFeedback(K=K, x_ref=ref), jnp.zeros(4), duration=20.0)
    assert float(jnp.max(jnp.abs(traj.xs[:1000, 0]))) < 1e-12  # nothing before the step
    assert float(traj.final_state[0]) == pytest.approx(1.0, abs=1e-2)


# ------------------------------------------------------------------ every preset in float32


def _double_pendulum_lqr():
    from pendjax.design import lqr
    from pendjax.plants import double_pendulum_cart

    plant = double_pendulum_cart()
    A, B = pj.linearize(plant)
    return plant, StateFeedback(K=lqr(A, B, np.eye(6), np.eye(1)).K, saturation=pj.Clip(20.0))


_SMALL, _WHEEL_SMALL = (0.0, 0.1, 0.0, 0.0), (0.1, 0.0, 0.0, 0.0)
#: Every controller preset on its document's plant, from a state the loop handles over a short horizon
#: (swing-ups from near hanging), and the double pendulum's LQR; (plant, controller, x0).
_FLOAT32_CASES = {
    "pole_placement_000": lambda: (cartpole_000(), presets.pole_placement_000(), _SMALL),
    "hybrid_000": lambda: (cartpole_000(), presets.hybrid_000(), (0.0, 3.0, 0.0, 0.5)),
    "smc_002": lambda: (cartpole_002(), presets.smc_002(), _SMALL),
    "smc_002_reference": lambda: (cartpole_002(), presets.smc_002(reference=SmoothStep(0.05, 0.02, 0.05)), _SMALL),
    "fl_002": lambda: (cartpole_002(), presets.fl_002(), _SMALL),
    "fl_002_reference": lambda: (cartpole_002(), presets.fl_002(reference=SmoothStep(0.05, 0.02, 0.05)), _SMALL),
    "lqr_003": lambda: (cartpole_003(), presets.lqr_003(), _SMALL),
    "energy_swing_up_003": lambda: (cartpole_003(), presets.energy_swing_up_003(), (0.0, 3.0, 0.0, 0.0)),
    "predictive_003": lambda: (cartpole_003(), presets.predictive_003(), _SMALL),
    "up_controller_004": lambda: (reaction_wheel_004(), presets.up_controller_004(), _WHEEL_SMALL),
    "switching_004": lambda: (reaction_wheel_004(), presets.switching_004(), _WHEEL_SMALL),
    "swing_up_004": lambda: (reaction_wheel_004(), presets.swing_up_004(), (3.0, 0.0, 0.0, 0.0)),
    "observer_feedback_004": lambda: (reaction_wheel_004(), presets.observer_feedback_004(), _WHEEL_SMALL),
    # Static fields holding numpy floats (a Python float is weak, an np.float64 is not).
    "predictive_003_np_period": lambda: (cartpole_003(), presets.predictive_003(period=np.float64(0.01)), _SMALL),
    "wheel_np_coulomb_sharpness": lambda: (
        reaction_wheel_004(coulomb_sharpness=np.float64(50.0)),
        presets.up_controller_004(),
        _WHEEL_SMALL,
    ),
    "double_pendulum_lqr": lambda: _double_pendulum_lqr() + ((0.0, 0.05, -0.03, 0.0, 0.0, 0.0),),
}


def test_float32_cases_cover_every_controller_preset():
    makers = {name for name in presets.__all__ if callable(getattr(presets, name)) and not name.isupper()}
    assert makers <= set(_FLOAT32_CASES)


def _assert_float32_close(t32, t64):
    for field in ("ts", "xs", "us"):
        a, b = getattr(t32, field), getattr(t64, field)
        assert a.dtype == jnp.float32, f"{field} is {a.dtype}"
        assert bool(jnp.all(jnp.isfinite(a))), field
        scale = float(jnp.max(jnp.abs(b))) + 1e-6
        err = float(jnp.max(jnp.abs(a.astype(jnp.float64) - b)))
        assert err <= 1e-3 * scale, f"{field}: max |float32 - float64| = {err:.3g} against a scale of {scale:.3g}"


_BATCH_TOO = ("smc_002", "energy_swing_up_003", "predictive_003", "double_pendulum_lqr")


@pytest.mark.parametrize("name", sorted(_FLOAT32_CASES))
def test_every_preset_runs_in_float32_close_to_float64(name):
    plant, ctrl, x0 = _FLOAT32_CASES[name]()
    x0 = jnp.asarray(x0, dtype=jnp.float64)
    t64 = pj.simulate(plant, ctrl, x0, duration=0.1)
    assert t64.xs.dtype == jnp.float64
    _assert_float32_close(pj.simulate(plant, ctrl, x0, duration=0.1, dtype=jnp.float32), t64)
    if name not in _BATCH_TOO:  # the laws are shared; the batched path is checked on a few (compile time)
        return
    batch = pj.simulate_batch(plant, ctrl, jnp.stack([x0, 0.5 * x0]), duration=0.1, dtype=jnp.float32)
    _assert_float32_close(jax.tree.map(lambda a: a[0], batch), t64)
    assert batch.xs.dtype == jnp.float32 and bool(jnp.all(jnp.isfinite(batch.xs)))
