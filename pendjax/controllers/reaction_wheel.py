"""004 reaction-wheel controllers: up/down switching on cos θ_p, swing-up by an unstable down controller."""

from __future__ import annotations

import dataclasses
from typing import Any, Self

import jax
import jax.numpy as jnp

from .._pytree import param, pytree_dataclass, static_field
from ..actuators import Hard, Saturation, Smoothing, blend, sharpness_of, with_sharpness
from ..plants.reaction_wheel import THETA_P, THETA_P_DOT, THETA_R_DOT, ReactionWheel
from .base import Controller

__all__ = ["UpDownSwitch", "friction_compensation"]


def _wrap(a):
    return (a + jnp.pi) % (2 * jnp.pi) - jnp.pi


def friction_compensation(model: ReactionWheel, x: jax.Array, smoothing: Smoothing | None = None) -> jax.Array:
    """The command that cancels the model's bearing friction: ``(b_v ω + τ_c sign ω) / k_m``, ``ω = θ̇_r - θ̇_p``.

    004 identifies the friction with the pendulum locked and adds it to the
    command ("u = -F(θ̇_r) + u_cl", with its sign convention); physically it
    acts on the relative speed, as in the plant model. ``smoothing``
    (default :class:`~pendjax.actuators.Hard`): the sign of ω, or its smooth
    surrogate ``tanh(k ω)`` (``k`` in s/rad).
    """
    omega = x[THETA_R_DOT] - x[THETA_P_DOT]
    s = (Hard() if smoothing is None else smoothing).sign(omega)
    return (model.viscous * omega + model.coulomb * s) / model.motor_gain


@pytree_dataclass
class UpDownSwitch(Controller):
    r"""Two state-feedback laws switched on ``cos θ_p`` (004).

    ``cos θ_p > 0`` (upper half): ``u = -K_up (θ_p, θ_r, θ̇_p, θ̇_r)`` with θ_p
    wrapped about 0; lower half: ``u = -K_down (θ_p - π, ...)`` wrapped about
    π. With ``K_down`` placed at the document's stable poles this holds the
    pendulum at whichever equilibrium is nearer; placed with right-half-plane
    poles (the document's "make the down controller unstable") it pumps the
    pendulum up from hanging until the up controller takes it. The wheel
    angle has a pole at 0 in the document's designs, so its gain is 0 and
    the wheel may keep turning.

    Parameters
    ----------
    K_up, K_down : (1, 4)
        Gains in our state order.
    model : ReactionWheel, optional
        For friction compensation (added when ``compensate_friction``).
    compensate_friction : bool
        Static.
    smoothing : Hard or Smooth
        Hard (default): switch; ``Smooth(k)``: blend with ``σ(k (cos θ_p - cos θ_s))``
        (and the friction compensation's sign as ``tanh(5 k ω)``).
    switch_angle : float
        θ_s: the up controller acts where ``|θ_p| < θ_s`` (wrapped; default
        π/2, the document's ``cos θ_p > 0``).
    """

    K_up: jax.Array
    K_down: jax.Array
    model: ReactionWheel | None = None
    compensate_friction: bool = static_field(default=False)
    smoothing: Smoothing = dataclasses.field(default_factory=Hard)
    saturation: Saturation | None = None
    switch_angle: float = param(default=1.5707963267948966, unit="rad", constraint="positive")

    def check(self) -> Self:
        """Validate the gains (finite, real) and the fields; return ``self``."""
        from .state_feedback import check_gain

        check_gain(self.K_up, "UpDownSwitch.K_up")
        check_gain(self.K_down, "UpDownSwitch.K_down")
        return super().check()

    def output(self, t: float | jax.Array, x: jax.Array, z: Any) -> jax.Array:
        x_up = x.at[THETA_P].set(_wrap(x[THETA_P]))
        x_down = x.at[THETA_P].set(_wrap(x[THETA_P] - jnp.pi))
        u_up = -jnp.atleast_2d(self.K_up) @ x_up
        u_down = -jnp.atleast_2d(self.K_down) @ x_down
        c = jnp.cos(x[THETA_P]) - jnp.cos(self.switch_angle)
        w = self.smoothing.step(c)
        u = blend(w, u_up, u_down)
        if self.compensate_friction and self.model is not None:
            # ω (rad/s) is switched five times sharper than cos θ_p (as the law was tuned: 100 against 20).
            sign = self.smoothing
            if sharpness_of(sign) is not None:
                sign = with_sharpness(sign, 5.0 * sharpness_of(sign))
            u = u + friction_compensation(self.model, x, sign)
        return u if self.saturation is None else self.saturation(u)
