"""Tunable hybrid families: swing-up, coast, capture and stabilisation as one set of parameters.

Smooth for gradients, hard for truth: ``build(params, smooth=True)`` blends
the modes with sigmoids and uses tanh signs and smooth limits (softplus
unless ``saturation_kind`` says otherwise);
``smooth=False`` is the real supervisor with hard switches, signs and the
hard actuator limit. As the sharpness grows the two converge
(``tests/test_hybrid.py``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

from .._pytree import register_fields
from ..controllers import BangBang, EnergySupervisor, EnergySwingUp, StateFeedback, UpDownSwitch
from ..design import PoleParametrization, acker, lqr
from ..linear import linearize
from .families import Family, _cartpole, _logit, _scalar, check_saturation_kind

__all__ = ["SwingUpFamily", "WheelSwingUpFamily"]

_PUMPS = ("energy", "bangbang")
_STABILIZERS = ("poles", "lqr")


def _angle(raw, top):
    """``raw`` (unconstrained) to an angle in (0, top)."""
    return jax.nn.sigmoid(raw) * top


@register_fields(meta=("pump", "stabilizer", "saturation_kind"))
@dataclasses.dataclass(frozen=True)
class SwingUpFamily(Family):
    r"""Pump + coast + capture + stabiliser for any cart-pole model, every parameter tunable.

    The controller is 003's supervisor (:class:`~pendjax.controllers.EnergySupervisor`):
    inside the capture angle the stabiliser, else coast (``u = 0``) when the
    pendulum energy exceeds ``E_coast``, else pump. Parameters:

    * ``pump="energy"``: Åström–Furuta energy pumping with cart centring,
      ``a = sat_{n g}(k (E - E0) sign(θ̇ cos θ) - k_x x - k_v ẋ)``: ``k``
      (m/s² per J), ``n`` (acceleration limit in g), ``k_x``, ``k_v``; all
      positive, as log-parameters;
    * ``pump="bangbang"``: 000's ``u = a sign(θ̇)`` with ``a`` a fraction of
      ``u_max`` in (0, 1) (a sigmoid);
    * ``capture``: the capture angle in (0, π/2) (a sigmoid);
    * ``coast``: ``E_coast`` in units of ``m g l`` (unconstrained; 0 is the
      upright's energy);
    * ``stabilizer="poles"``: the four closed-loop poles of the model
      linearised upright, ordered by their gaps (so poles that start
      together can spread; see :class:`~pendjax.design.PoleParametrization`);
      ``stabilizer="lqr"``: log-diagonal LQR weights.

    Parameters
    ----------
    model : cart-pole model
        The controller's nominal model (the simulated plant may differ).
    u_max : float
        Actuator limit (the hard limit of the real actuator).
    sharpness : float
        Of the smooth surrogates (the supervisor's sigmoids use 2.5 times it).
    saturation_kind : str
        The smooth actuator limit's :class:`~pendjax.actuators.Saturation`
        kind, one of :data:`~pendjax.tune.families.SMOOTH_SATURATIONS`.
    """

    model: Any
    u_max: float
    pump: str = "energy"
    stabilizer: str = "poles"
    sharpness: float = 20.0
    saturation_kind: str = "softplus"
    name = "swing-up"

    def __post_init__(self) -> None:
        check_saturation_kind(self)
        _cartpole(self.model, "SwingUpFamily", energy=True)
        if self.pump not in _PUMPS:
            raise ValueError(f"SwingUpFamily.pump must be one of {_PUMPS}, got {self.pump!r}")
        if self.stabilizer not in _STABILIZERS:
            raise ValueError(f"SwingUpFamily.stabilizer must be one of {_STABILIZERS}, got {self.stabilizer!r}")
        if not self.u_max > 0:
            raise ValueError(f"SwingUpFamily.u_max must be > 0, got {self.u_max!r}")

    @property
    def mgl(self) -> float | jax.Array:
        return self.model.m * self.model.g * self.model.l

    @property
    def _poles(self):
        return PoleParametrization(4, 0, kind="ordered")

    def init(  # type: ignore[override]
        self,
        k: float = 300.0,
        n: float = 1.0,
        k_x: float = 2.0,
        k_v: float = 2.0,
        amplitude: float = 0.99,
        capture_angle: float = float(np.deg2rad(30.0)),
        E_coast: float = 0.0,
        poles: Sequence[float] | ArrayLike = (-9.0, -9.5, -10.0, -10.5),
        Q_diag: Sequence[float] | ArrayLike = (1.0, 1.0, 1.0, 1.0),
        R_diag: Sequence[float] | ArrayLike = (1.0,),
    ) -> dict:
        """From physical values (``E_coast`` in units of m g l; ``amplitude`` a fraction of u_max)."""
        if not 0 < capture_angle < np.pi / 2:
            raise ValueError(f"capture_angle must be in (0, π/2) rad, got {capture_angle}")
        params = {"capture": _logit(_scalar(capture_angle) / (jnp.pi / 2)), "coast": _scalar(E_coast)}
        if self.pump == "energy":
            bad = [name for name, v in (("k", k), ("n", n), ("k_x", k_x), ("k_v", k_v)) if not float(v) > 0]
            if bad:
                raise ValueError(f"{bad} must be positive (they are tuned as logarithms)")
            params.update(
                log_k=jnp.log(_scalar(k)),
                log_n=jnp.log(_scalar(n)),
                log_kx=jnp.log(_scalar(k_x)),
                log_kv=jnp.log(_scalar(k_v)),
            )
        else:
            if not 0 < amplitude < 1:
                raise ValueError(f"amplitude must be in (0, 1) (a fraction of u_max), got {amplitude}")
            params["amplitude"] = _logit(_scalar(amplitude))
        if self.stabilizer == "poles":
            params["poles"] = self._poles.from_poles(np.asarray(poles, dtype=float))
        else:
            params.update(
                log_q=jnp.log(jnp.asarray(Q_diag, dtype=float)), log_r=jnp.log(jnp.asarray(R_diag, dtype=float))
            )
        return params

    def gain(self, params: Any) -> jax.Array:
        A, B = linearize(self.model)
        if self.stabilizer == "poles":
            return acker(A, B, self._poles.to_poles(params["poles"]))
        return lqr(A, B, jnp.diag(jnp.exp(params["log_q"])), jnp.diag(jnp.exp(params["log_r"]))).K

    def build(self, params: Any, smooth: bool) -> EnergySupervisor:
        pump: EnergySwingUp | BangBang
        if self.pump == "energy":
            pump = EnergySwingUp(
                model=self.model,
                k=jnp.exp(params["log_k"]),
                n=jnp.exp(params["log_n"]),
                k_x=jnp.exp(params["log_kx"]),
                k_v=jnp.exp(params["log_kv"]),
                smooth=smooth,
                sharpness=self.sharpness,
            )
        else:
            pump = BangBang(
                u_max=self.u_max * jax.nn.sigmoid(params["amplitude"]), smooth=smooth, sharpness=self.sharpness
            )
        return EnergySupervisor(
            model=self.model,
            stabilizer=StateFeedback(K=self.gain(params)),
            pump=pump,
            capture_angle=_angle(params["capture"], jnp.pi / 2),
            E_coast=params["coast"] * self.mgl,
            energy_scale=0.05 * self.mgl,
            smooth=smooth,
            sharpness=self.sharpness * 2.5,
            saturation=self.limit(smooth),
        )

    def physical(self, params: Any) -> dict:
        out: dict[str, Any] = {
            "capture_angle_deg": float(np.rad2deg(_angle(params["capture"], np.pi / 2))),
            "E_coast_mgl": float(params["coast"]),
        }
        if self.pump == "energy":
            out.update(
                {
                    name: float(np.exp(params[f"log_{key}"]))
                    for name, key in (("k", "k"), ("n", "n"), ("k_x", "kx"), ("k_v", "kv"))
                }
            )
        else:
            out["amplitude"] = float(jax.nn.sigmoid(params["amplitude"]))
        if self.stabilizer == "poles":
            out["poles"] = [float(p.real) for p in np.asarray(self._poles.to_poles(params["poles"]))]
        else:
            out["Q_diag"] = np.exp(np.asarray(params["log_q"])).tolist()
            out["R_diag"] = np.exp(np.asarray(params["log_r"])).tolist()
        out["K"] = np.asarray(self.gain(params))[0].tolist()
        return out


@register_fields(meta=("saturation_kind",))
@dataclasses.dataclass(frozen=True)
class WheelSwingUpFamily(Family):
    r"""004's swing-up as one tunable family: up and down state feedback switched on the pendulum angle.

    The down controller, placed on the model linearised at the hanging
    equilibrium, is deliberately unstable (004: poles ``5 ± 8.65j, 5, 0``):
    it pumps the pendulum up until ``|θ_p| < θ_s``, where the stable up
    controller takes it. Parameters: the up poles (two real, one pair,
    stable), the down poles (two real, one pair, unconstrained: ``"free"``),
    and the switching angle θ_s in (0, π) (a sigmoid).
    """

    model: Any
    u_max: float
    sharpness: float = 20.0
    saturation_kind: str = "softplus"
    name = "wheel swing-up"

    def __post_init__(self) -> None:
        check_saturation_kind(self)

    @property
    def _up(self):
        return PoleParametrization(2, 1, kind="independent")

    @property
    def _down(self):
        return PoleParametrization(2, 1, kind="free")

    def init(  # type: ignore[override]
        self,
        up: tuple[float, float, tuple[float, float]] = (-3.9, -0.05, (-3.9, 8.65)),
        down: tuple[float, float, tuple[float, float]] = (5.0, 0.0, (5.0, 8.65)),
        switch_angle: float = np.pi / 2,
    ) -> dict:
        """Poles as ``(real, real, (re, im))``; the document's up (its 0 as -0.05, stable) and down poles."""
        if not 0 < switch_angle < np.pi:
            raise ValueError(f"switch_angle must be in (0, π), got {switch_angle}")

        def poles(spec):
            r1, r2, (re, im) = spec
            return np.array([r1, r2, re + 1j * im, re - 1j * im])

        return {
            "up": self._up.from_poles(poles(up)),
            "down": self._down.from_poles(poles(down)),
            "switch": _logit(_scalar(switch_angle) / jnp.pi),
        }

    def gains(self, params: Any) -> tuple[jax.Array, jax.Array]:
        A_up, B_up = linearize(self.model)
        A_dn, B_dn = linearize(self.model, self.model.hanging())
        return acker(A_up, B_up, self._up.to_poles(params["up"])), acker(
            A_dn, B_dn, self._down.to_poles(params["down"])
        )

    def build(self, params: Any, smooth: bool) -> UpDownSwitch:
        K_up, K_down = self.gains(params)
        return UpDownSwitch(
            K_up=K_up,
            K_down=K_down,
            model=self.model,
            smooth=smooth,
            sharpness=self.sharpness,
            switch_angle=_angle(params["switch"], jnp.pi),
            saturation=self.limit(smooth),
        )

    def physical(self, params: Any) -> dict:
        K_up, K_down = self.gains(params)
        as_list = lambda p: [complex(v) if abs(complex(v).imag) > 0 else float(complex(v).real) for v in np.asarray(p)]  # noqa: E731
        return {
            "up_poles": as_list(self._up.to_poles(params["up"])),
            "down_poles": as_list(self._down.to_poles(params["down"])),
            "switch_angle_deg": float(np.rad2deg(_angle(params["switch"], np.pi))),
            "K_up": np.asarray(K_up)[0].tolist(),
            "K_down": np.asarray(K_down)[0].tolist(),
        }
