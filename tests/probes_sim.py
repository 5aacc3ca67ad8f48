"""Bad inputs to the simulator: plants, states, horizons, controllers, saturations, disturbances, batches, dtypes,
memory, step sizes, and what is checked inside ``jit``/``vmap``."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

import pendjax as pj
from bad_input_helpers import DT, K_LQR_000, N, ctrl, finite, plant, recorded, sim, sim_batch, x0
from pendjax.controllers import AngleSwitch, BangBang, Policy, SlidingMode, StateFeedback, UpDownSwitch, presets
from pendjax.plants import DoublePendulumCart, cartpole_002, reaction_wheel_004
from pendjax.sim.checks import StepSizeWarning, TrajectoryTooLarge
from probes import accepts, raises, warns

V = ValueError


def _cp(**changes):
    return plant().replace(**changes)


def _sf(K=None, **kw):
    return StateFeedback(K=ctrl().K if K is None else K, **kw)


# ------------------------------------------------------------------ user objects that get the protocol wrong


@jax.tree_util.register_static
class NoStateDim:
    input_dim = 1

    def dynamics(self, x, u, d=0.0):
        return x


@jax.tree_util.register_static
class WrongShape:
    state_dim, input_dim = 4, 1

    def dynamics(self, x, u, d=0.0):
        return x[:3]


@jax.tree_util.register_static
class TwoArgs:
    state_dim, input_dim = 4, 1

    def dynamics(self, x, u):
        return x


@jax.tree_util.register_static
class BadAngles:
    state_dim, input_dim, angle_indices = 4, 1, (5,)

    def dynamics(self, x, u, d=0.0):
        return x


@jax.tree_util.register_static
class UpdateOnly:
    def update(self, t, x, z):
        return jnp.zeros(1), z


def _two_outputs(x):
    return jnp.stack([x[0], x[1]])


def _bad_dot(x):
    return jnp.dot(x, jnp.ones(3))


@functools.cache
def _jit_finite():
    return jax.jit(lambda m: sim(plant=plant().replace(m=m)).is_finite())


@functools.cache
def _vmap_finite():
    return jax.vmap(lambda m: sim(plant=plant().replace(m=m)).is_finite())


def _no_step_warning(call):
    result, messages = recorded(call)
    return finite(result) and not any("StepSizeWarning" in m for m in messages)


PROBES = [
    # ---------------------------------------------------------------- plants
    raises("plant/negative-mass", lambda: sim(plant=_cp(m=-0.01)), V, r"CartPole\.m must be > 0 kg"),
    raises("plant/nan-length", lambda: sim(plant=_cp(l=float("nan"))), V, r"CartPole\.l must be finite"),
    raises("plant/inf-cart-mass", lambda: sim(plant=_cp(M=float("inf"))), V, r"CartPole\.M must be finite"),
    raises("plant/string-field", lambda: sim(plant=_cp(M="heavy")), V, r"CartPole\.M must be a real number"),
    raises("plant/zero-gravity", lambda: sim(plant=_cp(g=0.0)), V, r"CartPole\.g must be > 0"),
    raises("plant/negative-friction", lambda: sim(plant=_cp(f_c=-0.1)), V, r"CartPole\.f_c must be >= 0"),
    raises("plant/negative-inertia", lambda: sim(plant=_cp(J=-1e-3)), V, r"CartPole\.J must be >= 0"),
    raises(
        "plant/zero-motor-gain",
        lambda: sim(plant=_cp(force_per_input=0.0)),
        V,
        r"CartPole\.force_per_input must be != 0",
    ),
    raises(
        "plant/positive-back-emf",
        lambda: sim(plant=_cp(force_per_velocity=0.5)),
        V,
        r"CartPole\.force_per_velocity must be <= 0",
    ),
    raises("plant/a-string", lambda: sim(plant="000"), V, r"plant must be a plant: an object with dynamics"),
    raises("plant/none", lambda: sim(plant=None), V, r"plant must be a plant"),
    raises(
        "plant/batched-in-simulate",
        lambda: sim(plant=_cp(m=jnp.array([0.03, 0.04, 0.05]))),
        V,
        r"plant CartPole: dynamics.*field\(s\) \['m'\] are arrays: batch plants with simulate_batch",
    ),
    raises(
        "plant/no-state-dim",
        lambda: sim(plant=NoStateDim()),
        V,
        r"plant \(NoStateDim\) must have a positive "
        r"integer state_dim",
    ),
    raises(
        "plant/dynamics-wrong-shape",
        lambda: sim(plant=WrongShape()),
        V,
        r"plant WrongShape: dynamics returns shape \(3,\), expected \(4,\)",
    ),
    raises(
        "plant/dynamics-without-disturbance",
        lambda: sim(plant=TwoArgs()),
        V,
        r"plant TwoArgs: dynamics\(x, u, d\) fails",
    ),
    raises(
        "plant/angle-index-out-of-range",
        lambda: sim(plant=BadAngles()),
        V,
        r"angle_indices \(5,\) and rate_indices .* within the 4 states",
    ),
    raises(
        "plant/wheel-negative-inertia",
        lambda: sim(
            plant=reaction_wheel_004().replace(J_p=-1.0), controller=presets.up_controller_004(), x0=jnp.zeros(4)
        ),
        V,
        r"ReactionWheel\.J_p must be > 0",
    ),
    raises(
        "plant/double-pendulum-links",
        lambda: DoublePendulumCart(M=1.0, m1=0.1, m2=0.1, l1=0.3, l2=0.3, links="chain"),
        V,
        r"DoublePendulumCart\.links must be one of",
    ),
    # ---------------------------------------------------------------- initial states
    accepts("x0/list", lambda: sim(x0=[0.0, 0.1, 0.0, 0.0]), finite),
    accepts("x0/tuple", lambda: sim(x0=(0.0, 0.1, 0.0, 0.0)), finite),
    accepts("x0/python-ints", lambda: sim(x0=[0, 0, 0, 0]), lambda t: finite(t) and t.xs.dtype == jnp.float64),
    accepts("x0/numpy-int", lambda: sim(x0=np.zeros(4, dtype=np.int32)), lambda t: t.xs.dtype == jnp.float64),
    accepts("x0/numpy-float", lambda: sim(x0=np.array([0.0, 0.1, 0.0, 0.0])), finite),
    accepts(
        "x0/float32-sets-the-dtype",
        lambda: sim(x0=np.array([0.0, 0.1, 0.0, 0.0], np.float32)),
        lambda t: t.xs.dtype == jnp.float32 and finite(t),
    ),
    raises("x0/too-short", lambda: sim(x0=jnp.zeros(3)), V, r"x0 must have shape \(4,\) for CartPole"),
    raises(
        "x0/a-batch-to-simulate",
        lambda: sim(x0=jnp.zeros((2, 4))),
        V,
        r"x0 must have shape \(4,\).*got shape "
        r"\(2, 4\)",
    ),
    raises("x0/scalar", lambda: sim(x0=0.1), V, r"x0 must have shape \(4,\)"),
    raises("x0/nan", lambda: sim(x0=[0.0, float("nan"), 0.0, 0.0]), V, r"x0 must be finite"),
    raises("x0/inf", lambda: sim(x0=[0.0, 0.0, float("inf"), 0.0]), V, r"x0 must be finite"),
    raises("x0/strings", lambda: sim(x0=["0", "0.1", "0", "0"]), V, r"x0 must hold real numbers"),
    raises("x0/complex", lambda: sim(x0=[0, 0.1j, 0, 0]), V, r"x0 must hold real numbers.*complex numbers"),
    raises("x0/booleans", lambda: sim(x0=[True, False, False, False]), V, r"x0 must hold real numbers.*booleans"),
    raises("x0/none", lambda: sim(x0=None), V, r"x0 must hold real numbers"),
    raises("x0/ragged", lambda: sim(x0=[[0.0, 0.1], [0.0]]), V, r"x0 must be an array of real numbers"),
    raises("x0/dict", lambda: sim(x0={"theta": 0.1}), V, r"x0 must hold real numbers"),
    # ---------------------------------------------------------------- horizons and steps
    raises("dt/zero", lambda: sim(dt=0.0), V, r"dt must be a positive number of seconds, got 0\.0"),
    raises("dt/negative", lambda: sim(dt=-1e-3), V, r"dt must be a positive number of seconds"),
    raises("dt/nan", lambda: sim(dt=float("nan")), V, r"dt must be a positive number of seconds, got nan"),
    raises("dt/inf", lambda: sim(dt=float("inf")), V, r"dt must be a positive number of seconds, got inf"),
    raises("dt/string", lambda: sim(dt="1e-3"), V, r"dt must be a positive number of seconds, got '1e-3'"),
    raises("dt/bool", lambda: sim(dt=True), V, r"dt must be a positive number of seconds, got True"),
    raises("dt/none", lambda: sim(dt=None), V, r"dt must be a positive number of seconds"),
    raises("dt/array", lambda: sim(dt=np.array([1e-3, 2e-3])), V, r"dt must be a positive number of seconds"),
    accepts("dt/numpy-float32", lambda: sim(dt=np.float32(DT)), finite),
    accepts("dt/numpy-float64", lambda: sim(dt=np.float64(DT)), finite),
    accepts("dt/jax-scalar", lambda: sim(dt=jnp.asarray(DT)), finite),
    raises(
        "duration/negative",
        lambda: sim(n_steps=None, duration=-1.0),
        V,
        r"duration must be a positive number of seconds",
    ),
    raises("duration/zero", lambda: sim(n_steps=None, duration=0.0), V, r"duration must be a positive number"),
    raises(
        "duration/shorter-than-a-step",
        lambda: sim(n_steps=None, duration=DT / 4),
        V,
        r"duration \(.* s\) is shorter than half a step",
    ),
    raises(
        "duration/absurd-ratio",
        lambda: sim(n_steps=None, duration=1e300, dt=1e-300),
        V,
        r"duration / dt = .* steps, more than can be simulated",
    ),
    raises("duration/and-n-steps", lambda: sim(duration=1.0), V, r"give exactly one of duration \(s\) and n_steps"),
    raises("duration/neither", lambda: sim(n_steps=None), V, r"give exactly one of duration \(s\) and n_steps"),
    raises("n_steps/zero", lambda: sim(n_steps=0), V, r"n_steps must be a positive integer, got 0"),
    raises("n_steps/negative", lambda: sim(n_steps=-5), V, r"n_steps must be a positive integer, got -5"),
    raises("n_steps/float", lambda: sim(n_steps=4.0), V, r"n_steps must be a positive integer, got (float )?4\.0"),
    raises("n_steps/string", lambda: sim(n_steps="4"), V, r"n_steps must be a positive integer, got (str )?'4'"),
    raises("n_steps/bool", lambda: sim(n_steps=True), V, r"n_steps must be a positive integer, got True"),
    accepts("n_steps/numpy-int", lambda: sim(n_steps=np.int64(N)), lambda t: t.xs.shape == (N + 1, 4)),
    accepts("n_steps/jax-int", lambda: sim(n_steps=jnp.asarray(N)), lambda t: t.xs.shape == (N + 1, 4)),
    raises(
        "n_steps/billion-steps-out-of-memory",
        lambda: sim(n_steps=10**9),
        TrajectoryTooLarge,
        r"simulate: n_steps = 1000000000 with save_every = 1 .* more than the .* of memory available\. Record "
        r"fewer states with save_every",
    ),
    raises(
        "duration/days-at-a-millisecond",
        lambda: sim(n_steps=None, duration=1e7, dt=1e-3),
        MemoryError,
        r"n_steps = 10000000000 .* save_every",
    ),
    raises(
        "save_every/zero",
        lambda: sim(save_every=0),
        V,
        r"save_every must be a positive integer dividing "
        r"n_steps = 4",
    ),
    raises(
        "save_every/not-a-divisor",
        lambda: sim(save_every=3),
        V,
        r"save_every must be a positive integer "
        r"dividing n_steps = 4, got 3",
    ),
    raises("save_every/float", lambda: sim(save_every=2.0), V, r"save_every must be a positive integer dividing"),
    raises("method/unknown", lambda: sim(method="rk45"), V, r"method must be one of \['euler', 'rk4'\], got 'rk45'"),
    raises("method/upper-case", lambda: sim(method="RK4"), V, r"method must be one of .* got 'RK4'"),
    raises("method/none", lambda: sim(method=None), V, r"method must be one of .* got None"),
    raises("checkpoint/string", lambda: sim(checkpoint="yes"), V, r"checkpoint must be True or False, got str"),
    raises(
        "fold_parameters/string",
        lambda: sim(fold_parameters="yes"),
        V,
        r"fold_parameters must be True or False, got str",
    ),
    raises("t0/string", lambda: sim(t0="0"), V, r"t0 must be a finite number of seconds, got '0'"),
    raises("t0/nan", lambda: sim(t0=float("nan")), V, r"t0 must be a finite number of seconds, got nan"),
    raises("t0/array", lambda: sim(t0=np.zeros(2)), V, r"t0 must be a finite number of seconds"),
    raises("dtype/integer", lambda: sim(dtype=jnp.int32), V, r"dtype must be a floating dtype .* got int32"),
    raises("dtype/unknown", lambda: sim(dtype="banana"), V, r"dtype must be a floating dtype .* got 'banana'"),
    raises("dtype/complex", lambda: sim(dtype=jnp.complex64), V, r"dtype must be a floating dtype .* complex64"),
    # ---------------------------------------------------------------- step size against the loop's fastest mode
    warns(
        "step/rk4-beyond-the-886-per-s-pole",
        lambda: sim(controller=_sf(jnp.array(K_LQR_000)), dt=0.01),
        StepSizeWarning,
        r"dt = 0\.01 s is beyond rk4's stability limit for the closed loop of CartPole and "
        r"StateFeedback: its fastest linear mode at the upright equilibrium is 886\.\d 1/s, so \|λ\| dt = 8\.86 > "
        r"2\.785",
    ),
    warns(
        "step/euler-limit",
        lambda: sim(method="euler", dt=0.25),
        StepSizeWarning,
        r"dt = 0\.25 s is beyond euler's stability limit .* = 2\.5 > 2\.0",
    ),
    warns(
        "step/sampled-law-plant-mode",
        lambda: sim(controller=pj.Sampled(ctrl(), 0.3), dt=0.3),
        StepSizeWarning,
        r"beyond rk4's stability limit for the plant CartPole: its fastest linear mode .* 18\.72 1/s",
    ),
    accepts("step/small-step-no-warning", lambda: _no_step_warning(lambda: sim()), bool),
    # ---------------------------------------------------------------- controllers
    raises(
        "controller/a-string",
        lambda: sim(controller="lqr"),
        V,
        r"controller must be a controller: an object "
        r"with output",
    ),
    raises("controller/none", lambda: sim(controller=None), V, r"controller must be a controller.*got NoneType"),
    raises(
        "controller/plain-function",
        lambda: sim(controller=lambda x: -x[1]),
        V,
        r"controller must be a controller.*wrap it: pendjax\.controllers\.Policy",
    ),
    raises(
        "controller/update-without-period",
        lambda: sim(controller=UpdateOnly()),
        V,
        r"controller \(UpdateOnly\) defines update\(\) but no period",
    ),
    raises(
        "controller/gain-wrong-width",
        lambda: sim(controller=_sf(jnp.ones((1, 3)))),
        V,
        r"controller StateFeedback does not fit CartPole \(state of shape \(4,\)\)",
    ),
    raises(
        "controller/gain-3d",
        lambda: sim(controller=_sf(jnp.ones((2, 1, 4)))),
        V,
        r"StateFeedback\.K must be \(m, n\), got shape \(2, 1, 4\)",
    ),
    raises(
        "controller/gain-nan",
        lambda: sim(controller=_sf(jnp.array([[jnp.nan, 0, 0, 0]]))),
        V,
        r"StateFeedback\.K must be finite",
    ),
    raises(
        "controller/gain-strings",
        lambda: sim(controller=_sf(np.array([["a", "b", "c", "d"]]))),
        V,
        r"StateFeedback\.K must be a real \(m, n\) array",
    ),
    raises(
        "controller/two-inputs-for-one",
        lambda: sim(controller=Policy(_two_outputs)),
        V,
        r"controller Policy returns an input of shape \(2,\); CartPole takes \(1,\)",
    ),
    raises(
        "controller/does-not-fit",
        lambda: sim(controller=Policy(_bad_dot)),
        V,
        r"controller Policy does not fit CartPole",
    ),
    raises(
        "controller/reference-nan",
        lambda: sim(controller=_sf(x_ref=jnp.array([0, jnp.nan, 0, 0]))),
        V,
        r"StateFeedback\.x_ref must be finite",
    ),
    raises(
        "controller/reference-wrong-shape",
        lambda: sim(controller=_sf(x_ref=jnp.zeros(3))),
        V,
        r"controller StateFeedback does not fit CartPole",
    ),
    raises(
        "controller/sampled-period-not-a-multiple",
        lambda: sim(controller=pj.Sampled(ctrl(), 0.0105), dt=1e-3),
        V,
        r"controller period 0\.0105 s must be a whole multiple of dt = 0\.001 s",
    ),
    raises(
        "controller/sampled-period-below-dt",
        lambda: sim(controller=pj.Sampled(ctrl(), 5e-4), dt=1e-3),
        V,
        r"controller period 0\.0005 s must be a whole multiple of dt",
    ),
    raises(
        "controller/sampled-period-negative",
        lambda: pj.Sampled(ctrl(), -0.01),
        V,
        r"Sampled\.period must be a positive number of seconds",
    ),
    raises(
        "controller/smc-negative-slope",
        lambda: sim(controller=presets.smc_002().replace(lam=-3.0), plant=cartpole_002()),
        V,
        r"SlidingMode\.lam must be > 0",
    ),
    raises(
        "controller/smc-unknown-switching",
        lambda: SlidingMode(model=cartpole_002(), switching="bang"),
        V,
        r"SlidingMode\.switching must be a switching function",
    ),
    raises(
        "controller/hybrid-negative-capture-angle",
        lambda: sim(controller=AngleSwitch(stabilizer=ctrl(), swing_up=BangBang(0.45), theta_s=-0.5)),
        V,
        r"AngleSwitch\.theta_s must be > 0",
    ),
    raises("controller/bang-bang-negative-force", lambda: sim(controller=BangBang(-0.45)), V, r"BangBang\.\w+ must be"),
    raises(
        "controller/up-down-gain-nan",
        lambda: sim(
            plant=reaction_wheel_004(),
            x0=jnp.zeros(4),
            controller=UpDownSwitch(K_up=jnp.array([[jnp.nan, 0, 0, 0]]), K_down=jnp.zeros((1, 4))),
        ),
        V,
        r"UpDownSwitch\.K_up must be finite",
    ),
    # ---------------------------------------------------------------- saturations
    raises(
        "saturation/negative-limit",
        lambda: sim(controller=_sf(saturation=pj.Clip(-0.45))),
        V,
        r"Clip\.u_max must be > 0 input units",
    ),
    raises(
        "saturation/zero-limit",
        lambda: sim(controller=_sf(saturation=pj.Clip(0.0))),
        V,
        r"Clip\.u_max must be > 0",
    ),
    raises(
        "saturation/string-limit",
        lambda: sim(controller=_sf(saturation=pj.Clip("0.45"))),
        V,
        r"Clip\.u_max must be a real number",
    ),
    raises(
        "saturation/nan-sharpness",
        lambda: sim(controller=_sf(saturation=pj.actuators.TanhClip(0.45, float("nan")))),
        V,
        r"TanhClip\.sharpness must be finite",
    ),
    raises(
        "saturation/negative-sharpness",
        lambda: sim(controller=_sf(saturation=pj.SoftplusClip(0.45, -5.0))),
        V,
        r"SoftplusClip\.sharpness must be > 0",
    ),
    raises(
        "saturation/unknown-kind",
        lambda: pj.actuators.saturation("sigmoid", 0.45),
        V,
        r"saturation kind must be one of \('hard', 'tanh', 'softplus', 'algebraic', 'polynomial'\), got 'sigmoid'",
    ),
    # ---------------------------------------------------------------- disturbances
    raises(
        "disturbance/a-number",
        lambda: sim(disturbance=3.0),
        V,
        r"disturbance must be a signal, a callable "
        r"d\(t\).*got float",
    ),
    raises("disturbance/a-string", lambda: sim(disturbance="push"), V, r"disturbance must be a signal.*got str"),
    raises(
        "disturbance/pulse-negative-duration",
        lambda: sim(disturbance=pj.Pulse(0.1, 0.0, -0.1)),
        V,
        r"disturbance: Pulse\.duration must be > 0 s",
    ),
    raises(
        "disturbance/pulse-nan-height",
        lambda: sim(disturbance=pj.Pulse(float("nan"), 0.0, 0.1)),
        V,
        r"disturbance: Pulse\.magnitude must be finite",
    ),
    raises(
        "disturbance/impulse-zero-width",
        lambda: sim(disturbance=pj.Impulse(0.1, 0.0, 0.0)),
        V,
        r"disturbance: Impulse\.width must be > 0 s",
    ),
    raises(
        "disturbance/step-negative-start",
        lambda: sim(disturbance=pj.Step(0.1, -1.0)),
        V,
        r"disturbance: Step\.start must be >= 0 s",
    ),
    raises(
        "disturbance/sum-with-a-bad-part",
        lambda: sim(disturbance=pj.signals.Sum((pj.Pulse(0.1, 0.0, 0.1), pj.Pulse(0.1, 0.0, -0.1)))),
        V,
        r"disturbance: Pulse\.duration must be > 0",
    ),
    raises(
        "disturbance/vector-valued",
        lambda: sim(disturbance=lambda t: jnp.ones(3) * t),
        V,
        r"plant CartPole: dynamics\(x, u, d\) fails .* a disturbance of shape \(3,\)",
    ),
    raises(
        "disturbance/no-time-argument",
        lambda: sim(disturbance=lambda: 0.0),
        V,
        r"disturbance function cannot be called as d\(t\) with a scalar time",
    ),
    accepts("disturbance/a-function-of-time", lambda: sim(disturbance=lambda t: 0.0 * t), finite),
    # ---------------------------------------------------------------- batches
    raises(
        "batch/negative-mass-member-2",
        lambda: sim_batch(plant=_cp(m=jnp.array([0.03, 0.03, -0.03])), plant_axis=0),
        V,
        r"CartPole\.m must be (finite and )?> 0 kg",
    ),
    raises(
        "batch/nan-length-member-1",
        lambda: sim_batch(plant=_cp(l=jnp.array([0.07, jnp.nan, 0.07])), plant_axis=0),
        V,
        r"CartPole\.l must be finite",
    ),
    raises(
        "batch/shared-nan-field",
        lambda: sim_batch(plant=_cp(m=jnp.array([0.03, 0.03, 0.03]), g=float("nan")), plant_axis=0),
        V,
        r"CartPole\.g must be finite",
    ),
    raises(
        "batch/nan-state-member-2",
        lambda: sim_batch(x0=jnp.zeros((3, 4)).at[2, 1].set(jnp.nan)),
        V,
        r"x0 must be finite: member 2 of the batch \(x0_axis=0\)",
    ),
    raises(
        "batch/gain-nan-member-1",
        lambda: sim_batch(
            controller=pj.stack([ctrl(), ctrl().replace(K=ctrl().K * jnp.nan), ctrl()]), controller_axis=0
        ),
        V,
        r"controller: .*K.* must be finite; member 1 of the batch \(controller_axis=0\)",
    ),
    raises(
        "batch/saturation-member-negative",
        lambda: sim_batch(
            controller=pj.stack([_sf(saturation=pj.Clip(u)) for u in (0.45, -0.45, 0.45)]), controller_axis=0
        ),
        V,
        r"controller: Clip\.u_max must be finite and > 0 input units; member 1",
    ),
    raises(
        "batch/disturbance-member-bad",
        lambda: sim_batch(disturbance=pj.Pulse(0.1, 0.0, jnp.array([0.1, -0.1, 0.1])), disturbance_axis=0),
        V,
        r"disturbance: Pulse\.duration must be finite and > 0 s; member 1",
    ),
    raises(
        "batch/mismatched-sizes",
        lambda: sim_batch(plant=_cp(m=jnp.full(3, 0.03)), plant_axis=0, x0=jnp.zeros((4, 4))),
        V,
        r"the batched arguments must share one batch size, got 3 \(plant\.m\), 4 \(x0\)",
    ),
    raises(
        "batch/axis-negative",
        lambda: sim_batch(x0_axis=-1),
        V,
        r"x0_axis must be None or a non-negative integer, got -1",
    ),
    raises("batch/axis-string", lambda: sim_batch(x0_axis="0"), V, r"x0_axis must be None or a non-negative integer"),
    raises("batch/axis-bool", lambda: sim_batch(x0_axis=True), V, r"x0_axis must be None or a non-negative integer"),
    raises("batch/no-axis", lambda: sim_batch(x0_axis=None), V, r"at least one of plant_axis, controller_axis"),
    raises(
        "batch/axis-beyond-the-array",
        lambda: sim_batch(x0_axis=2),
        V,
        r"x0 is batched along axis 2 but its leaf x0 has shape \(3, 4\)",
    ),
    raises("batch/member-state-too-short", lambda: sim_batch(x0=jnp.zeros((3, 3))), V, r"x0 must have shape \(4,\)"),
    raises(
        "batch/plant-field-2d",
        lambda: sim_batch(plant=_cp(m=jnp.full((3, 2), 0.03)), plant_axis=0),
        V,
        r"plant CartPole: dynamics.*field\(s\) \['m'\] are arrays",
    ),
    raises("batch/layout-unknown", lambda: sim_batch(layout="soa"), V, r"layout must be one of"),
    raises(
        "batch/layout-components-impossible",
        lambda: sim_batch(controller=pj.stack([ctrl()] * 3), controller_axis=0, layout="components"),
        V,
        r"layout='components' is not possible here: the controller must be shared",
    ),
    raises("batch/shard-string", lambda: sim_batch(shard="yes"), V, r"shard must be True, False or None"),
    raises(
        "batch/out-of-memory",
        lambda: sim_batch(x0=jnp.zeros((100, 4)), n_steps=10**8),
        TrajectoryTooLarge,
        r"simulate_batch: n_steps = 100000000 with save_every = 1 records 100 rollouts × .* split the batch into "
        r"chunks",
    ),
    accepts(
        "batch/list-of-lists",
        lambda: sim_batch(x0=[[0.0, 0.1, 0.0, 0.0]] * 3),
        lambda t: t.xs.shape == (3, N + 1, 4) and finite(t),
    ),
    accepts(
        "batch/plant-axis-with-only-shared-fields",
        lambda: sim_batch(plant_axis=0),
        lambda t: t.xs.shape == (3, N + 1, 4),
    ),
    # ---------------------------------------------------------------- inside jit and vmap: static facts, value flags
    accepts("jit/negative-mass-is-a-nan-flag", lambda: _jit_finite()(-0.03), lambda ok: not bool(ok)),
    accepts("jit/good-mass-is-finite", lambda: _jit_finite()(0.0378), lambda ok: bool(ok)),
    accepts(
        "vmap/bad-members-flagged-alone",
        lambda: _vmap_finite()(jnp.array([0.03, -0.03, 0.03])),
        lambda ok: np.asarray(ok).tolist() == [True, False, True],
    ),
    raises(
        "vmap/state-shape-is-still-checked",
        lambda: jax.vmap(lambda x: sim(x0=x).xs)(jnp.zeros((2, 3))),
        V,
        r"x0 must have shape \(4,\)",
    ),
    raises(
        "jit/traced-n-steps",
        lambda: jax.jit(lambda n: sim(n_steps=n).xs)(4),
        V,
        r"n_steps is static .* give a concrete integer, not a traced value",
    ),
    raises(
        "jit/traced-dt",
        lambda: jax.jit(lambda dt: sim(dt=dt).xs)(DT),
        V,
        r"dt is static .* give a concrete number, not a traced value",
    ),
    raises(
        "jit/memory-is-a-static-fact",
        lambda: jax.jit(lambda x: sim(x0=x, n_steps=10**9).xs)(x0()),
        TrajectoryTooLarge,
        r"simulate: n_steps = 1000000000",
    ),
]
