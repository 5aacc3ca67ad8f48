import contextlib
import functools
import io
import re
from pathlib import Path

import control
import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm
from scipy.signal import cont2discrete

import pendjax as pj
from pendjax.design import lqr
from pendjax.linear import closed_loop, from_statespace, to_statespace


def _random_system(rng, n, m, p=1):
    return rng.normal(size=(n, n)), rng.normal(size=(n, m)), rng.normal(size=(p, n))


@pytest.mark.parametrize("seed", range(5))
def test_ctrb_and_obsv_equal_python_control(seed):
    rng = np.random.default_rng(seed)
    n, m, p = 2 + seed, 1 + seed % 2, 1 + (seed + 1) % 2
    A, B, C = _random_system(rng, n, m, p)
    np.testing.assert_allclose(pj.ctrb(A, B), control.ctrb(A, B), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(pj.obsv(A, C), control.obsv(A, C), rtol=1e-12, atol=1e-12)


def test_rank_and_condition_number():
    A, B = pj.linearize(pj.plants.cartpole_000())
    rep = pj.controllability(A, B)
    Wc = np.asarray(rep.matrix)
    assert int(rep.rank) == np.linalg.matrix_rank(Wc) == 4
    assert float(rep.cond) == pytest.approx(np.linalg.cond(Wc), rel=1e-10)
    # Measuring only the cart velocity loses the positions: not observable.
    rep = pj.observability(A, np.array([[0.0, 0.0, 1.0, 0.0]]))
    assert int(rep.rank) == np.linalg.matrix_rank(np.asarray(rep.matrix)) < 4
    # The 004 document's outputs (θ_p, θ_r) observe everything.
    A, B = pj.linearize(pj.plants.reaction_wheel_004())
    C = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0]])
    assert int(pj.observability(A, C).rank) == 4


@pytest.mark.parametrize("seed", range(3))
def test_c2d_equals_scipy_and_python_control(seed):
    rng = np.random.default_rng(10 + seed)
    A, B, C = _random_system(rng, 3 + seed, 1 + seed % 2)
    dt = 0.05
    Ad, Bd = pj.c2d(A, B, dt)
    Ad_ref, Bd_ref, *_ = cont2discrete((A, B, C, np.zeros((1, B.shape[1]))), dt, method="zoh")
    np.testing.assert_allclose(Ad, Ad_ref, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(Bd, Bd_ref, rtol=1e-10, atol=1e-12)
    sysd = control.c2d(control.ss(A, B, C, 0), dt, "zoh")
    np.testing.assert_allclose(Bd, sysd.B, rtol=1e-10, atol=1e-12)


def test_c2d_is_differentiable_in_dt():
    A, B = pj.linearize(pj.plants.cartpole_002())
    f = lambda dt: jnp.sum(pj.c2d(A, B, dt).B)
    h = 1e-6
    fd = (f(0.01 + h) - f(0.01 - h)) / (2 * h)
    assert float(jax.grad(f)(0.01)) == pytest.approx(float(fd), rel=1e-7)


def test_statespace_round_trip():
    A, B = pj.linearize(pj.plants.cartpole_003())
    sys = to_statespace(A, B)
    assert isinstance(sys, control.StateSpace)
    A2, B2, C2, D2 = from_statespace(sys)
    np.testing.assert_array_equal(A2, A)
    np.testing.assert_array_equal(B2, B)
    np.testing.assert_array_equal(C2, np.eye(4))
    np.testing.assert_array_equal(D2, np.zeros((4, 1)))
    assert to_statespace(A, B, dt=0.01).dt == 0.01


def test_linearize_is_differentiable_in_plant_parameters():
    plant = pj.plants.cartpole_000()
    # d A[θ̈, θ] / d m for the uniform rod, against central differences.
    f = lambda m: pj.linearize(plant.replace(m=m)).A[3, 1]
    h = 1e-7
    fd = (f(plant.m + h) - f(plant.m - h)) / (2 * h)
    assert float(jax.grad(f)(plant.m)) == pytest.approx(float(fd), rel=1e-6)


def test_linearize_rejects_a_wrong_operating_point():
    with pytest.raises(ValueError, match="x_eq"):
        pj.linearize(pj.plants.cartpole_000(), x_eq=jnp.zeros(3))


class _OpaqueRod:
    """A plant that is not a pytree (its parameters are attributes JAX does not see): linearised eagerly."""

    state_dim, input_dim, angle_indices = 2, 1, (0,)

    def __init__(self, g_over_l):
        self.g_over_l = g_over_l

    def dynamics(self, x, u, disturbance=0.0):
        return jnp.stack([x[1], self.g_over_l * jnp.sin(x[0]) + u[0]])


@pj.plant_dataclass
class _BranchingRod:
    """A pytree plant whose dynamics read a parameter in Python (jit cannot trace it; eager jacfwd can)."""

    g_over_l: float = 10.0
    state_dim = 2
    input_dim = 1
    angle_indices = (0,)

    def dynamics(self, x, u, disturbance=0.0):
        gain = 2.0 if float(self.g_over_l) > 5.0 else 1.0
        return jnp.stack([x[1], gain * self.g_over_l * jnp.sin(x[0]) + u[0]])


def test_linearize_jitted_and_eager_paths_agree_and_compile_one_program_per_structure():
    """A pytree plant is linearised by one jitted program per structure (its parameters traced: new values
    reuse it), equal to the eager jacfwd to rounding and inside a caller's jit and vmap; a plant with static
    leaves takes the eager jacfwd, so a change to it is seen, and so do dynamics that read values in Python."""
    import warnings

    from pendjax.linear import _linearize

    seen = []

    def listener(event, duration, **_):
        if event == "/jax/core/compile/backend_compile_duration":
            seen.append(duration)

    plants = [
        pj.plants.cartpole_003(),
        pj.plants.reaction_wheel_004(),
        pj.plants.double_pendulum_cart(),
        pj.plants.qube_servo2(),
    ]
    for plant in plants:
        n, m = plant.state_dim, plant.input_dim
        x = jnp.asarray(np.random.default_rng(n).normal(size=n))
        for args in ((None, None), (x, [0.2] * m)):
            A, B = pj.linearize(plant, *args)
            A0, B0 = _linearize(plant, *args, n=n, m=m)  # the same function, run eagerly
            np.testing.assert_allclose(A, A0, rtol=1e-13, atol=1e-13 * float(jnp.max(jnp.abs(A0))))
            np.testing.assert_allclose(B, B0, rtol=1e-13, atol=1e-13 * float(jnp.max(jnp.abs(B0))))
        # New parameter values: the same program.
        jax.monitoring.register_event_duration_secs_listener(listener)
        try:
            pj.linearize(plant.replace(g=9.0))
        finally:
            jax.monitoring.unregister_event_duration_listener(listener)
        assert not seen, type(plant).__name__
    plant = pj.plants.cartpole_000()
    ms = jnp.array([0.03, 0.04])
    batched = jax.jit(jax.vmap(lambda m_: pj.linearize(plant.replace(m=m_)).A))(ms)
    for i, m_ in enumerate(ms):
        np.testing.assert_allclose(batched[i], pj.linearize(plant.replace(m=float(m_))).A, rtol=1e-14, atol=1e-12)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pj.plants.NotAPytreeWarning)
        rod = _OpaqueRod(10.0)
        assert float(pj.linearize(rod).A[1, 0]) == 10.0
        rod.g_over_l = 20.0
        assert float(pj.linearize(rod).A[1, 0]) == 20.0
    assert float(pj.linearize(_BranchingRod()).A[1, 0]) == 20.0


def test_matrix_shape_errors_name_the_argument():
    with pytest.raises(ValueError, match="A must be square"):
        pj.ctrb(np.zeros((2, 3)), np.zeros((2, 1)))
    with pytest.raises(ValueError, match="B must have shape"):
        pj.ctrb(np.zeros((3, 3)), np.zeros((2, 1)))


# ---------------------------------------------------------------- python-control, both ways
#
# Plants pendjax does not ship, written with python-control: a DC motor (the
# classic J = 0.01, b = 0.1, K = 0.01, R = 1, L = 0.5 servo, state (θ, ω, i),
# measured angle) and a double integrator. The rollouts below share one
# shape (3 states, 1000 steps of 1 ms), so they compile few programs.

DT, N_STEPS = 1e-3, 1000
D_LOAD = 0.2  # a constant input disturbance, V


def _dc_motor(b=0.1):
    J, k, R, L = 0.01, 0.01, 1.0, 0.5
    A = [[0, 1, 0], [0, -b / J, k / J], [0, -k / L, -R / L]]
    return control.ss(
        A, [[0], [0], [1 / L]], [[1, 0, 0]], 0, states=["theta", "omega", "i"], inputs=["V"], outputs=["theta"]
    )


def _double_integrator():
    return control.ss([[0, 1], [0, 0]], [[0], [1]], [[1, 0]], 0, states=["p", "v"], inputs=["F"], outputs=["p"])


MOTOR_Q, MOTOR_R = np.diag([100.0, 0.1, 0.01]), np.eye(1)


@functools.cache
def _motor_gain():
    """python-control's LQR gain of the motor (pendjax's own is checked against it in the round trip)."""
    K, *_ = control.lqr(_dc_motor(), MOTOR_Q, MOTOR_R)
    return np.asarray(K)


def _state_feedback_oracle(sys, K):
    """python-control's own closed loop of u = v - K x for any C, D: the states as extra outputs, fed back."""
    n, m, p = sys.nstates, sys.ninputs, sys.noutputs
    measured = control.ss(sys.A, sys.B, np.vstack([sys.C, np.eye(n)]), np.vstack([sys.D, np.zeros((n, m))]), sys.dt)
    return control.feedback(measured, np.hstack([np.zeros((m, p)), K]), sign=-1)[:p, :]


def _cost(plant, K, xp=jnp):
    """∫ θ² + 0.01 u² dt from θ = 0.5 rad under the load; ``xp=np`` sums outside JAX (no eager op to compile)."""
    traj = pj.simulate(
        plant, pj.StateFeedback(K=K), np.array([0.5, 0.0, 0.0]), disturbance=pj.Step(D_LOAD), n_steps=N_STEPS, dt=DT
    )
    xs, us = (xp.asarray(a) for a in (traj.xs, traj.us))
    return DT * (xp.sum(xs[:, 0] ** 2) + 1e-2 * xp.sum(us**2))


_value_and_grad = jax.jit(jax.value_and_grad(_cost, argnums=(0, 1)))


def test_to_statespace_of_a_plant_linearises_it_and_dt_samples_it():
    plant = pj.plants.cartpole_003()
    sys = pj.to_statespace(plant)
    A, B = pj.linearize(plant)
    np.testing.assert_array_equal(sys.A, A)
    np.testing.assert_array_equal(sys.B, B)
    np.testing.assert_array_equal(sys.C, np.eye(4))
    assert sys.isctime(strict=True) and sys.state_labels == list(plant.state_names) == sys.output_labels
    down = pj.to_statespace(plant, x_eq=plant.hanging(), C=[0, 1, 0, 0])
    np.testing.assert_array_equal(down.A, pj.linearize(plant, plant.hanging()).A)
    assert down.noutputs == 1
    # dt samples the continuous model: as python-control's own zero-order hold.
    sysd, ref = pj.to_statespace(plant, dt=0.01), control.c2d(sys, 0.01, "zoh")
    assert sysd.dt == 0.01
    np.testing.assert_allclose(sysd.A, ref.A, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(sysd.B, ref.B, rtol=1e-10, atol=1e-12)
    # A python-control system through a LinearPlant and back: the same system, labels included.
    motor = _dc_motor()
    back = pj.to_statespace(pj.LinearPlant.from_statespace(motor))
    for M in "ABCD":
        np.testing.assert_array_equal(getattr(back, M), getattr(motor, M))
    assert (back.state_labels, back.input_labels, back.output_labels) == (
        motor.state_labels,
        motor.input_labels,
        motor.output_labels,
    )
    A2, B2, C2, D2 = pj.from_statespace(motor)
    np.testing.assert_array_equal(C2, motor.C)


def test_statespace_conversions_reject_bad_arguments():
    A, B = np.zeros((2, 2)), np.ones((2, 1))
    with pytest.raises(ValueError, match="B must be given"):
        to_statespace(A)
    with pytest.raises(ValueError, match="B must not be given"):
        to_statespace(pj.plants.cartpole_000(), B)
    with pytest.raises(ValueError, match="x_eq and u_eq"):
        to_statespace(A, B, x_eq=np.zeros(2))
    with pytest.raises(ValueError, match="A must be finite"):
        to_statespace(np.full((2, 2), np.nan), B)
    with pytest.raises(ValueError, match="A must be real"):
        to_statespace(A + 1j, B)
    with pytest.raises(ValueError, match=r"C must have shape \(p, 2\)"):
        to_statespace(A, B, C=np.eye(3))
    with pytest.raises(ValueError, match=r"D must have shape \(1, 1\)"):
        to_statespace(A, B, C=[1, 0], D=np.zeros((2, 1)))
    for dt in (-0.1, float("inf"), True, "0.1"):
        with pytest.raises(ValueError, match="dt must be None"):
            to_statespace(A, B, dt=dt)
    with pytest.raises(TypeError, match="A is traced"):
        jax.jit(lambda a: to_statespace(a, B).A)(jnp.asarray(A))
    with pytest.raises(TypeError, match=r"control.ss\(sys\)"):
        from_statespace(control.tf([1], [1, 1]))
    with pytest.raises(TypeError, match="must be a control.StateSpace"):
        from_statespace((A, B))


def test_linear_plant_follows_the_plant_protocol():
    sys = _dc_motor()
    plant = pj.LinearPlant.from_statespace(sys)
    info = pj.plants.describe(plant)
    assert (info.state_dim, info.input_dim, info.angle_indices) == (3, 1, ())
    lin = pj.linearize(plant)
    np.testing.assert_array_equal(lin.A, sys.A)  # exactly: jacfwd of a linear map
    np.testing.assert_array_equal(lin.B, sys.B)
    np.testing.assert_array_equal(plant.linear_model()[0], sys.A)
    np.testing.assert_array_equal(plant.outputs(jnp.array([[0.3, 1.0, 2.0]])), [[0.3]])
    # Matrices as lists, a single-input B as a vector; angles with the default rates (positions then velocities).
    pend = pj.LinearPlant([[0, 1], [9.81, 0]], [0, 1], angle_indices=[0])
    assert pend.B.shape == (2, 1) and pend.rate_indices == (1,) and jax.tree.leaves(pend)[0].shape == (2, 2)
    np.testing.assert_array_equal(pend.upright(), [0.0, 0.0])
    with pytest.raises(ValueError, match="discrete time"):
        pj.LinearPlant.from_statespace(control.c2d(sys, 0.01))
    with pytest.raises(TypeError, match=r"control.ss\(sys\)"):
        pj.LinearPlant.from_statespace(control.tf([1], [1, 1, 0]))
    with pytest.raises(ValueError, match=r"LinearPlant.A must be a square matrix"):
        pj.LinearPlant(np.zeros((2, 3)), np.zeros((2, 1))).check()
    with pytest.raises(ValueError, match=r"LinearPlant.B must have shape \(2, m\)"):
        pj.simulate(
            pj.LinearPlant(np.zeros((2, 2)), np.zeros((3, 1))),
            pj.StateFeedback(K=jnp.zeros((1, 2))),
            jnp.zeros(2),
            n_steps=2,
        )
    with pytest.raises(ValueError, match=r"LinearPlant.D must have shape \(1, 1\)"):
        pj.LinearPlant(np.zeros((2, 2)), np.ones((2, 1)), C=[[1.0, 0.0]], D=np.zeros((2, 1))).check()
    with pytest.raises(ValueError, match="LinearPlant.A must be finite"):
        pj.LinearPlant(np.full((2, 2), np.inf), np.ones((2, 1))).check()
    with pytest.raises(ValueError, match="angle_indices"):
        pj.LinearPlant(np.zeros((2, 2)), np.ones((2, 1)), angle_indices=(2,)).check()
    with pytest.raises(ValueError, match="no hanging equilibrium"):
        pend.hanging()


def test_linear_plant_rollout_matches_solve_ivp_forced_response_and_expm():
    sys = _dc_motor()
    plant = pj.LinearPlant.from_statespace(sys)
    K = _motor_gain()
    x0 = np.array([0.5, 0.0, 0.0])
    traj = pj.simulate(plant, pj.StateFeedback(K=K), x0, disturbance=pj.Step(D_LOAD), n_steps=N_STEPS, dt=DT)
    ts = np.asarray(traj.ts)
    A, B, Kn = sys.A, sys.B, np.asarray(K)
    A_cl, b = A - B @ Kn, (B * D_LOAD)[:, 0]
    ref = solve_ivp(lambda t, x: A_cl @ x + b, (0.0, ts[-1]), x0, method="DOP853", rtol=1e-10, atol=1e-12, t_eval=ts)
    np.testing.assert_allclose(traj.xs, ref.y.T, rtol=1e-8, atol=1e-9)  # DOP853 at rtol 1e-10 is the floor
    # The disturbance enters at the input: python-control's closed loop driven by its input v = d.
    resp = control.forced_response(closed_loop(sys, Kn), ts, np.full(ts.size, D_LOAD), x0, return_x=True)
    np.testing.assert_allclose(traj.xs, resp.states.T, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(plant.outputs(traj.xs)[:, 0], resp.outputs, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(traj.us[:, 0], -(np.asarray(traj.xs[:-1]) @ Kn.T)[:, 0], rtol=1e-12)
    # A batch of motors (one friction per member) against the matrix exponential of each closed loop.
    members = [pj.LinearPlant.from_statespace(_dc_motor(b)) for b in (0.05, 0.1, 0.2)]
    batch = pj.simulate_batch(
        pj.stack(members),
        pj.StateFeedback(K=K),
        x0,
        plant_axis=0,
        x0_axis=None,
        disturbance=pj.Step(D_LOAD),
        n_steps=N_STEPS,
        dt=DT,
    )
    for i, p in enumerate(members):
        aug = np.zeros((4, 4))
        aug[:3, :3], aug[:3, 3] = np.asarray(p.A) - B @ Kn, b
        exact = expm(aug * ts[-1]) @ np.append(x0, 1.0)
        np.testing.assert_allclose(batch.xs[i, -1], exact[:3], rtol=1e-9, atol=1e-11)


def test_gradients_through_the_linear_plant_match_central_differences():
    plant = pj.LinearPlant.from_statespace(_dc_motor())
    K = _motor_gain()
    _, (g_plant, g_K) = _value_and_grad(plant, K)
    assert isinstance(g_plant, pj.LinearPlant)
    rng = np.random.default_rng(3)
    V_A = rng.normal(size=(3, 3)) * np.array([[0, 1, 0], [0, 1, 1], [0, 1, 1]])  # the physical entries
    V_K = rng.normal(size=(1, 3))
    h = 1e-6
    fd_A = (_cost(plant.replace(A=plant.A + h * V_A), K, np) - _cost(plant.replace(A=plant.A - h * V_A), K, np)) / (
        2 * h
    )
    fd_K = (_cost(plant, K + h * V_K, np) - _cost(plant, K - h * V_K, np)) / (2 * h)
    assert float(jnp.sum(g_plant.A * V_A)) == pytest.approx(float(fd_A), rel=1e-6)
    assert float(jnp.sum(g_K * V_K)) == pytest.approx(float(fd_K), rel=1e-6)
    np.testing.assert_array_equal(g_plant.C, np.zeros((1, 3)))  # C does not enter the dynamics


def test_round_trip_statespace_to_lqr_to_closed_loop_equals_control_feedback():
    sys = _dc_motor()
    plant = pj.LinearPlant.from_statespace(sys)
    K = np.asarray(lqr(*pj.linearize(plant), MOTOR_Q, MOTOR_R).K)  # pendjax's synthesis on the imported matrices
    np.testing.assert_allclose(K, _motor_gain(), rtol=1e-8)
    full = control.ss(sys.A, sys.B, np.eye(3), 0)
    tuned_design = pj.StateFeedback(K=jnp.asarray(K), saturation=pj.Clip(12.0))  # the limit is left out
    for cl in (closed_loop(plant, K), closed_loop(sys, tuned_design)):
        ref = control.feedback(full, K, sign=-1)
        np.testing.assert_allclose(cl.A, ref.A, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(cl.B, ref.B, rtol=1e-10, atol=1e-12)
        oracle = _state_feedback_oracle(sys, K)
        for M in "ABCD":
            np.testing.assert_allclose(getattr(cl, M), getattr(oracle, M), rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(
            np.sort_complex(cl.poles()), np.sort_complex(np.linalg.eigvals(sys.A - sys.B @ K)), rtol=1e-10
        )
        assert cl.state_labels == sys.state_labels and cl.output_labels == ["theta"]
    T = np.linspace(0.0, 1.0, 101)
    np.testing.assert_allclose(
        control.step_response(closed_loop(plant, K), T).outputs,
        control.step_response(_state_feedback_oracle(sys, K), T).outputs,
        rtol=1e-10,
        atol=1e-12,
    )
    # A set point drives the loop: pendjax's StateFeedback with x_ref against the closed loop's step response.
    r = np.array([1.0, 0.0, 0.0])
    law = pj.StateFeedback(K=jnp.asarray(K), x_ref=jnp.asarray(r))
    cl_r = closed_loop(plant, law, input="reference")
    assert cl_r.input_labels == ["theta_ref", "omega_ref", "i_ref"]
    np.testing.assert_allclose(cl_r.B, (control.feedback(full, K) * K).B, rtol=1e-10)
    traj = pj.simulate(plant, law, np.zeros(3), n_steps=N_STEPS, dt=DT)
    ts = np.asarray(traj.ts)
    resp = control.forced_response(cl_r, ts, np.outer(r, np.ones(ts.size)), return_x=True)
    np.testing.assert_allclose(traj.xs, resp.states.T, rtol=1e-8, atol=1e-10)


def test_closed_loop_of_a_sampled_controller_is_the_zoh_loop_and_the_rollout():
    sys = _dc_motor()
    plant = pj.LinearPlant.from_statespace(sys)
    K = _motor_gain()
    period = 0.01
    cl = closed_loop(plant, pj.Sampled(pj.StateFeedback(K=jnp.asarray(K)), period))
    ref = control.feedback(control.c2d(control.ss(sys.A, sys.B, np.eye(3), 0), period, "zoh"), K, sign=-1)
    assert cl.dt == ref.dt == period
    np.testing.assert_allclose(cl.A, ref.A, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(cl.B, ref.B, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(closed_loop(pj.to_statespace(plant, dt=period), K).A, cl.A, rtol=1e-12, atol=1e-14)
    x0 = np.array([0.5, 0.0, 0.0])
    traj = pj.simulate(
        plant,
        pj.Sampled(pj.StateFeedback(K=jnp.asarray(K)), period),
        x0,
        disturbance=pj.Step(D_LOAD),
        n_steps=N_STEPS,
        dt=DT,
    )
    hold = round(period / DT)
    samples = np.arange(0, N_STEPS + 1, hold)
    resp = control.forced_response(cl, samples * DT, np.full(samples.size, D_LOAD), x0, return_x=True)
    np.testing.assert_allclose(traj.xs[samples], resp.states.T, rtol=1e-9, atol=1e-11)
    with pytest.raises(ValueError, match="discrete time already"):
        closed_loop(control.c2d(sys, period), pj.Sampled(pj.StateFeedback(K=jnp.asarray(K)), period))


def test_round_trip_gain_tuned_by_gradient_descent_then_exported():
    sys = _double_integrator()
    motor = _dc_motor()
    plant = pj.LinearPlant.from_statespace(motor)
    K = jnp.asarray(_motor_gain()) * 0.5  # a detuned start
    opt = optax.adam(0.05)
    state = opt.init(K)
    costs = []
    for _ in range(6):
        value, (_, g) = _value_and_grad(plant, K)
        costs.append(float(value))
        updates, state = opt.update(g, state)
        K = optax.apply_updates(K, updates)
    assert costs[-1] < costs[0]
    K = np.asarray(K)
    cl = closed_loop(motor, K)
    oracle = _state_feedback_oracle(motor, K)
    for M in "ABCD":
        np.testing.assert_allclose(getattr(cl, M), getattr(oracle, M), rtol=1e-10, atol=1e-12)
    assert np.all(cl.poles().real < 0)
    # A second plant pendjax does not ship: the double integrator, placed by python-control, exported by us.
    di = pj.LinearPlant.from_statespace(sys)
    K_di = control.acker(sys.A, sys.B, [-1.0, -2.0])
    ref = control.feedback(control.ss(sys.A, sys.B, np.eye(2), 0), K_di, sign=-1)
    np.testing.assert_allclose(closed_loop(di, K_di).A, ref.A, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(np.sort(closed_loop(di, K_di).poles().real), [-2.0, -1.0], rtol=1e-10)
    T = np.linspace(0, 5, 51)
    np.testing.assert_allclose(
        control.step_response(closed_loop(sys, K_di), T).outputs,
        control.step_response(ref, T).outputs[0, 0],
        rtol=1e-10,
        atol=1e-12,
    )


@pytest.mark.parametrize("seed", range(3))
def test_closed_loop_of_random_mimo_systems_equals_control_feedback(seed):
    rng = np.random.default_rng(20 + seed)
    n, m, p = 3 + seed, 1 + seed % 2 + 1, 2
    sys = control.ss(rng.normal(size=(n, n)), rng.normal(size=(n, m)), rng.normal(size=(p, n)), rng.normal(size=(p, m)))
    K = rng.normal(size=(m, n))
    cl, oracle = closed_loop(sys, K), _state_feedback_oracle(sys, K)
    for M in "ABCD":
        np.testing.assert_allclose(getattr(cl, M), getattr(oracle, M), rtol=1e-10, atol=1e-12)
    full = control.ss(sys.A, sys.B, np.eye(n), 0)
    np.testing.assert_allclose(closed_loop((sys.A, sys.B), K).A, control.feedback(full, K).A, rtol=1e-12)


def test_closed_loop_rejects_bad_arguments():
    sys = _double_integrator()
    with pytest.raises(ValueError, match=r"K must have shape \(1, 2\)"):
        closed_loop(sys, np.ones((1, 3)))
    with pytest.raises(TypeError, match="K must be a gain"):
        closed_loop(sys, "lqr")
    with pytest.raises(ValueError, match="input must be 'u' or 'reference'"):
        closed_loop(sys, np.ones(2), input="r")
    with pytest.raises(ValueError, match="input='reference'"):
        closed_loop(sys, pj.StateFeedback(K=jnp.ones((1, 2)), x_ref=jnp.ones(2)))
    A, B = sys.A, sys.B
    observer = pj.controllers.ObserverFeedback(K=jnp.ones((1, 2)), L=jnp.ones((2, 1)), A=A, B=B, C=sys.C)
    with pytest.raises(TypeError, match="internal state"):
        closed_loop(sys, observer)
    with pytest.raises(TypeError, match=r"control.ss\(sys\)"):
        closed_loop(control.tf([1], [1, 0, 0]), np.ones(2))
    with pytest.raises(ValueError, match="x_eq and u_eq"):
        closed_loop(sys, np.ones(2), x_eq=np.zeros(2))
    with pytest.raises(ValueError, match="K must be finite"):
        closed_loop(sys, [np.nan, 1.0])


def test_readme_python_control_example_runs():
    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    code = re.search(r"<!-- interop: python-control -->\n```python\n(.*?)```", text, flags=re.S).group(1)
    ns = {"__name__": "__readme__"}
    with contextlib.redirect_stdout(io.StringIO()) as out:
        exec(compile(code, "README.md", "exec"), ns)
    # The exported loop is A - BK of the README's motor and gain, and it is stable.
    A, B = np.asarray(ns["motor"].A), np.asarray(ns["motor"].B)
    K = np.asarray(ns["K"])
    np.testing.assert_allclose(
        np.sort_complex(ns["loop"].poles()), np.sort_complex(np.linalg.eigvals(A - B @ K)), rtol=1e-10
    )
    np.testing.assert_allclose(np.asarray(ns["loop"].A), A - B @ K, atol=1e-10)
    assert np.all(np.linalg.eigvals(A - B @ K).real < 0)
    assert ns["cart_rod"].nstates == 4 and "theta(3 s)" in out.getvalue()
