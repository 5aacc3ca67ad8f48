"""Independent numpy models and scipy integration, written from the documents' equations.

Nothing here imports pendjax's dynamics: these are the oracles the JAX code
is checked against.
"""

import numpy as np
from scipy.integrate import solve_ivp


def cartpole_rhs(p, x, u, d=0.0):
    """003's equations (1)-(2) solved as a 2×2 linear system with numpy."""
    pos, th, xd, thd = x
    F = p["p1"] * u + p["p2"] * xd + d
    Jp = p["J"] + p["m"] * p["l"] ** 2
    ml = p["m"] * p["l"]
    Mq = np.array([[p["M"] + p["m"], ml * np.cos(th)], [ml * np.cos(th), Jp]])
    rhs = np.array([F + ml * np.sin(th) * thd**2 - p["f_c"] * xd, ml * p["g"] * np.sin(th) - p["f_p"] * thd])
    xdd, thdd = np.linalg.solve(Mq, rhs)
    return np.array([xd, thd, xdd, thdd])


def reaction_wheel_rhs(p, x, u, d=0.0):
    """Pendulum torque balance and wheel torque balance, friction on the relative speed."""
    thp, thr, thpd, thrd = x
    w = thrd - thpd
    coul = np.sign(w) if p["sharp"] is None else np.tanh(p["sharp"] * w)
    tau = p["k"] * u - p["bv"] * w - p["tc"] * coul
    return np.array([thpd, thrd, (p["m"] * p["g"] * p["l"] * np.sin(thp) - tau + d) / p["J_p"], tau / p["J_r"]])


def params_of(plant):
    """A plain dict of the plant's parameters, for the numpy models."""
    from pendjax.plants import CartPole

    if isinstance(plant, CartPole):
        return dict(
            M=plant.M,
            m=plant.m,
            l=plant.l,
            J=plant.J,
            f_c=plant.f_c,
            f_p=plant.f_p,
            g=plant.g,
            p1=plant.force_per_input,
            p2=plant.force_per_velocity,
        ), cartpole_rhs
    return dict(
        J_p=plant.J_p,
        J_r=plant.J_r,
        m=plant.m,
        l=plant.l,
        g=plant.g,
        k=plant.motor_gain,
        bv=plant.viscous,
        tc=plant.coulomb,
        sharp=plant.coulomb_sharpness,
    ), reaction_wheel_rhs


def saturated_feedback(K, u_max):
    K = np.atleast_2d(np.asarray(K, dtype=float))
    return lambda x: float(np.clip(-(K @ x)[0], -u_max, u_max))


def solve_continuous(plant, law, x0, t_final, dt):
    """DOP853 at rtol 1e-10 with the law evaluated inside the vector field."""
    p, rhs = params_of(plant)
    ts = np.arange(int(round(t_final / dt)) + 1) * dt
    sol = solve_ivp(
        lambda t, x: rhs(p, x, law(x)),
        (0, ts[-1]),
        np.asarray(x0, float),
        method="DOP853",
        rtol=1e-10,
        atol=1e-12,
        t_eval=ts,
    )
    return sol.y.T


def solve_sampled(plant, law, x0, t_final, period):
    """DOP853 over each hold interval with the input fixed at its sampled value."""
    p, rhs = params_of(plant)
    n = int(round(t_final / period))
    x = np.asarray(x0, float)
    out = [x]
    for k in range(n):
        u = law(x)
        sol = solve_ivp(
            lambda t, y: rhs(p, y, u), (k * period, (k + 1) * period), x, method="DOP853", rtol=1e-10, atol=1e-12
        )
        x = sol.y[:, -1]
        out.append(x)
    return np.array(out)
