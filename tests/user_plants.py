"""Two plants written as a user would write them, without pendjax.

Nothing below imports pendjax: each plant is a plain frozen dataclass
registered with ``jax.tree_util.register_dataclass``, with
``dynamics(x, u, disturbance=0.0)``, ``state_dim``, ``input_dim``,
``angle_indices``, ``check()`` and ``replace(**kw)``; angles are 0 upright
and states are positions then velocities, as pendjax expects.

* :class:`UserQube`: the Quanser QUBE-Servo 2 rotary pendulum, written from
  the equations in Quanser's workbook form (their positive direction of the
  pendulum angle, converted at the boundary), independently of
  ``pendjax.plants.FurutaPendulum``.
* :class:`GymCartPole`: the physics of OpenAI gym's ``CartPole-v1``, in
  continuous time.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp


def _first(u):
    """The single input of ``u`` given as a scalar or an array of one entry."""
    return jnp.reshape(jnp.asarray(u), (-1,))[0]


@functools.partial(
    jax.tree_util.register_dataclass,
    data_fields=["Rm", "kt", "km", "mr", "Lr", "mp", "Lp", "Dr", "Dp", "g"],
    meta_fields=[],
)
@dataclasses.dataclass(frozen=True)
class UserQube:
    """QUBE-Servo 2: arm angle θ, pendulum angle α (0 upright), input the motor voltage V.

    State ``(θ, α, θ̇, α̇)`` in rad and rad/s. α is positive when the
    pendulum's top leans in the direction of increasing θ. Quanser's
    workbook measures the pendulum angle the other way, ``a = -α``; in its
    variables the equations are (with the rod's inertia about its centre,
    ``Jp = mp Lp²/12``, kept in the ``sin² a`` term as the rigid body has it,
    which the workbook drops)::

        (mp Lr² + Jr + (Jp + ¼ mp Lp²) sin² a) θ̈ - ½ mp Lp Lr cos a ä
            + 2 (Jp + ¼ mp Lp²) sin a cos a θ̇ ȧ + ½ mp Lp Lr sin a ȧ² = τ - Dr θ̇
        -½ mp Lp Lr cos a θ̈ + (Jp + ¼ mp Lp²) ä - (Jp + ¼ mp Lp²) sin a cos a θ̇²
            - ½ mp g Lp sin a = -Dp ȧ - d

    with ``Jr = mr Lr²/3`` (the arm as a rod about one end) and the motor
    torque ``τ = kt (V - km θ̇) / Rm``. ``d`` is a torque on the pendulum
    joint, positive in the direction of α. The amplifier limits V to
    ``u_max = ±10 V``.
    """

    Rm: float = 8.4  # ohm
    kt: float = 0.042  # N m/A
    km: float = 0.042  # V s/rad
    mr: float = 0.095  # kg
    Lr: float = 0.085  # m
    mp: float = 0.024  # kg
    Lp: float = 0.129  # m
    Dr: float = 0.0005  # N m s/rad
    Dp: float = 0.0005  # N m s/rad
    g: float = 9.81  # m/s^2

    state_dim = 4
    input_dim = 1
    angle_indices = (1,)
    u_max = 10.0  # V, the rig's amplifier limit (not used by the dynamics)

    def dynamics(self, x, u, disturbance=0.0):
        th_d = x[2]
        a, a_d = -x[1], -x[3]  # Quanser's pendulum angle and rate
        sa, ca = jnp.sin(a), jnp.cos(a)
        Jr = self.mr * self.Lr**2 / 3.0
        Jp = self.mp * self.Lp**2 / 12.0
        Jpp = Jp + 0.25 * self.mp * self.Lp**2  # about the pendulum's pivot
        h = 0.5 * self.mp * self.Lp * self.Lr
        tau = self.kt * (_first(u) - self.km * th_d) / self.Rm
        M = jnp.array([[self.mp * self.Lr**2 + Jr + Jpp * sa**2, -h * ca], [-h * ca, Jpp]])
        rhs = jnp.array(
            [
                tau - self.Dr * th_d - 2.0 * Jpp * sa * ca * th_d * a_d - h * sa * a_d**2,
                Jpp * sa * ca * th_d**2 + 0.5 * self.mp * self.g * self.Lp * sa - self.Dp * a_d - disturbance,
            ]
        )
        th_dd, a_dd = jnp.linalg.solve(M, rhs)
        return jnp.stack([x[2], x[3], th_dd, -a_dd])

    def check(self):
        for name in ("Rm", "kt", "mr", "Lr", "mp", "Lp", "g"):
            if not float(jnp.min(jnp.asarray(getattr(self, name)))) > 0:
                raise ValueError(f"UserQube.{name} must be > 0")
        for name in ("km", "Dr", "Dp"):
            if not float(jnp.min(jnp.asarray(getattr(self, name)))) >= 0:
                raise ValueError(f"UserQube.{name} must be >= 0")
        return self

    def replace(self, **changes):
        return dataclasses.replace(self, **changes)


@functools.partial(
    jax.tree_util.register_dataclass, data_fields=["masscart", "masspole", "length", "gravity"], meta_fields=[]
)
@dataclasses.dataclass(frozen=True)
class GymCartPole:
    """OpenAI gym's ``CartPole-v1`` physics in continuous time, state ``(x, θ, ẋ, θ̇)``, input the force in N.

    Gym's equations (Florian 2007, a uniform pole of half-length ``length``,
    no friction), as its ``step`` writes them::

        temp = (F + polemass_length θ̇² sin θ) / total_mass
        θ̈ = (g sin θ - cos θ temp) / (length (4/3 - masspole cos² θ / total_mass))
        ẍ = temp - polemass_length θ̈ cos θ / total_mass

    with ``polemass_length = masspole · length``. Gym's θ is already 0
    upright (positive towards +x at the top); only the state order differs:
    gym has ``(x, ẋ, θ, θ̇)``. Gym steps by explicit Euler with
    ``tau = 0.02 s``; here the vector field is left to the integrator. Gym
    applies ``±force_mag = ±10 N``, so ``u_max = 10`` is the natural limit.
    ``d`` is an extra force on the cart in N.
    """

    masscart: float = 1.0  # kg
    masspole: float = 0.1  # kg
    length: float = 0.5  # m, half the pole's length
    gravity: float = 9.8  # m/s^2

    state_dim = 4
    input_dim = 1
    angle_indices = (1,)
    u_max = 10.0  # N, gym's force_mag

    def dynamics(self, x, u, disturbance=0.0):
        theta, theta_dot = x[1], x[3]
        force = _first(u) + disturbance
        total_mass = self.masspole + self.masscart
        polemass_length = self.masspole * self.length
        costheta, sintheta = jnp.cos(theta), jnp.sin(theta)
        temp = (force + polemass_length * theta_dot**2 * sintheta) / total_mass
        thetaacc = (self.gravity * sintheta - costheta * temp) / (
            self.length * (4.0 / 3.0 - self.masspole * costheta**2 / total_mass)
        )
        xacc = temp - polemass_length * thetaacc * costheta / total_mass
        return jnp.stack([x[2], theta_dot, xacc, thetaacc])

    def check(self):
        for name in ("masscart", "masspole", "length", "gravity"):
            if not float(jnp.min(jnp.asarray(getattr(self, name)))) > 0:
                raise ValueError(f"GymCartPole.{name} must be > 0")
        return self

    def replace(self, **changes):
        return dataclasses.replace(self, **changes)


def make_qube(**kw):
    return UserQube(**kw)


def make_gym_cartpole(**kw):
    return GymCartPole(**kw)
