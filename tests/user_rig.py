"""A user's own rig and controller family, written here and not in pendjax.

Nothing below imports pendjax: the plant is a plain frozen dataclass
registered with JAX, the controller a duck-typed object with ``output``,
the family a plain class with ``init``/``build``/``physical``. The tests
(``test_workbench.py``) put them through pendjax's public API and through
``pendjax tune --config`` with factory strings (``user_rig:make_plant``).
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp


@functools.partial(jax.tree_util.register_dataclass, data_fields=["m", "l", "b", "g"], meta_fields=[])
@dataclasses.dataclass(frozen=True)
class MotorPendulum:
    """A pendulum on a motor shaft: ``m l² θ̈ = m g l sin θ - b θ̇ + τ + d``, state ``(θ, θ̇)``, θ = 0 upright."""

    m: float = 0.2
    l: float = 0.3
    b: float = 0.01
    g: float = 9.81

    state_dim = 2
    input_dim = 1
    angle_indices = (0,)

    def dynamics(self, x, u, disturbance=0.0):
        torque = jnp.reshape(jnp.asarray(u), (-1,))[0] + disturbance
        theta_ddot = (self.m * self.g * self.l * jnp.sin(x[0]) - self.b * x[1] + torque) / (self.m * self.l**2)
        return jnp.stack([x[1], theta_ddot])

    def check(self):
        for name in ("m", "l", "g"):
            if not float(jnp.min(jnp.asarray(getattr(self, name)))) > 0:
                raise ValueError(f"MotorPendulum.{name} must be > 0")
        return self

    def replace(self, **changes):
        return dataclasses.replace(self, **changes)


@functools.partial(jax.tree_util.register_dataclass, data_fields=["kp", "kd"], meta_fields=["u_max", "smooth"])
@dataclasses.dataclass(frozen=True)
class PDLaw:
    """``τ = sat(-kp θ - kd θ̇)``: hard clip, or ``u_max tanh(·/u_max)`` when smooth."""

    kp: float
    kd: float
    u_max: float = 0.4
    smooth: bool = False

    def output(self, t, x, z):
        v = -self.kp * x[0] - self.kd * x[1]
        tau = self.u_max * jnp.tanh(v / self.u_max) if self.smooth else jnp.clip(v, -self.u_max, self.u_max)
        return jnp.reshape(tau, (1,))


class PDFamily:
    """Log-parametrised PD gains, a family by protocol only."""

    name = "user PD"

    def __init__(self, u_max: float = 0.4):
        self.u_max = u_max

    def __repr__(self):
        return f"PDFamily(u_max={self.u_max})"

    def init(self, kp: float = 1.0, kd: float = 0.05):
        return {"log_kp": jnp.log(jnp.asarray(kp)), "log_kd": jnp.log(jnp.asarray(kd))}

    def build(self, params, smooth):
        return PDLaw(jnp.exp(params["log_kp"]), jnp.exp(params["log_kd"]), self.u_max, smooth)

    def physical(self, params):
        return {"kp": float(jnp.exp(params["log_kp"])), "kd": float(jnp.exp(params["log_kd"]))}


def make_plant(**kw):
    return MotorPendulum(**kw)


def make_family(plant, u_max: float = 0.4):
    return PDFamily(u_max)
