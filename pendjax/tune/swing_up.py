"""Tunable hybrid families: swing-up, coast, capture and stabilisation as one set of parameters.

Smooth for gradients, hard for truth: ``build(params, smooth=True)`` blends
the modes with sigmoids and uses tanh signs and the family's smooth
``limit``; ``smooth=False`` is its :func:`~pendjax.actuators.harden`, the
real supervisor with hard switches, signs and the hard actuator limit. As the sharpness grows the two converge
(``tests/test_hybrid.py``).
"""

from __future__ import annotations

import dataclasses
import inspect
from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

from .._pytree import register_fields
from ..actuators import Saturation, Smooth
from ..controllers import BangBang, EnergySupervisor, EnergySwingUp, StateFeedback, UpDownSwitch
from ..design import PoleParametrization, acker, lqr
from ..linear import linearize
from .families import Family, _cartpole, _logit, _scalar, check_limit, check_smoothing, limit_u_max, sharper

__all__ = ["SwingUpFamily", "EnergyPump", "BangBangPump", "PoleStabilizer", "LQRStabilizer", "WheelSwingUpFamily"]


def _angle(raw, top):
    """``raw`` (unconstrained) to an angle in (0, top)."""
    return jax.nn.sigmoid(raw) * top


def _positive(values: dict) -> dict:
    bad = [name for name, v in values.items() if not float(v) > 0]
    if bad:
        raise ValueError(f"{bad} must be positive (they are tuned as logarithms)")
    return values


@register_fields
@dataclasses.dataclass(frozen=True)
class EnergyPump:
    r"""Åström–Furuta energy pumping with cart centring, a part of :class:`SwingUpFamily`.

    ``a = sat_{n g}(k (E - E0) sign(θ̇ cos θ) - k_x x - k_v ẋ)``
    (:class:`~pendjax.controllers.EnergySwingUp`): ``k`` (m/s² per J),
    ``n`` (acceleration limit in g), ``k_x``, ``k_v``; all positive, tuned as
    log-parameters ``log_k``, ``log_n``, ``log_kx``, ``log_kv``.

    A pump is any object with ``init(**classical) -> dict`` (its entries of
    the family's parameters), ``build(params, family) -> controller`` (the
    smooth law, from the family's ``smoothing`` and ``limit``) and
    ``physical(params) -> dict``.
    """

    def init(self, k: float = 300.0, n: float = 1.0, k_x: float = 2.0, k_v: float = 2.0) -> dict:
        _positive({"k": k, "n": n, "k_x": k_x, "k_v": k_v})
        return {
            "log_k": jnp.log(_scalar(k)),
            "log_n": jnp.log(_scalar(n)),
            "log_kx": jnp.log(_scalar(k_x)),
            "log_kv": jnp.log(_scalar(k_v)),
        }

    def build(self, params: Any, family: Any) -> EnergySwingUp:
        return EnergySwingUp(
            model=family.model,
            k=jnp.exp(params["log_k"]),
            n=jnp.exp(params["log_n"]),
            k_x=jnp.exp(params["log_kx"]),
            k_v=jnp.exp(params["log_kv"]),
            smoothing=family.smoothing,
        )

    def physical(self, params: Any) -> dict:
        return {
            name: float(np.exp(params[f"log_{key}"]))
            for name, key in (("k", "k"), ("n", "n"), ("k_x", "kx"), ("k_v", "kv"))
        }


@register_fields
@dataclasses.dataclass(frozen=True)
class BangBangPump:
    """000's ``u = a sign(θ̇)``, ``a`` a fraction of the family's ``u_max`` in (0, 1) (a sigmoid of ``amplitude``)."""

    def init(self, amplitude: float = 0.99) -> dict:
        if not 0 < amplitude < 1:
            raise ValueError(f"amplitude must be in (0, 1) (a fraction of u_max), got {amplitude}")
        return {"amplitude": _logit(_scalar(amplitude))}

    def build(self, params: Any, family: Any) -> BangBang:
        return BangBang(u_max=limit_u_max(family) * jax.nn.sigmoid(params["amplitude"]), smoothing=family.smoothing)

    def physical(self, params: Any) -> dict:
        return {"amplitude": float(jax.nn.sigmoid(params["amplitude"]))}


@register_fields
@dataclasses.dataclass(frozen=True)
class PoleStabilizer:
    """The stabiliser's closed-loop poles on the model linearised upright, real and ordered by their gaps.

    So poles that start together can spread (see
    :class:`~pendjax.design.PoleParametrization`); parameter ``poles``. A
    stabiliser is any object with ``init(**classical) -> dict``,
    ``gain(params, model) -> K`` and ``physical(params) -> dict``.
    """

    @property
    def parametrization(self) -> PoleParametrization:
        return PoleParametrization(4, 0, kind="ordered")

    def init(self, poles: Sequence[float] | ArrayLike = (-9.0, -9.5, -10.0, -10.5)) -> dict:
        return {"poles": self.parametrization.from_poles(np.asarray(poles, dtype=float))}

    def gain(self, params: Any, model: Any) -> jax.Array:
        A, B = linearize(model)
        return acker(A, B, self.parametrization.to_poles(params["poles"]))

    def physical(self, params: Any) -> dict:
        return {"poles": [float(p.real) for p in np.asarray(self.parametrization.to_poles(params["poles"]))]}


@register_fields
@dataclasses.dataclass(frozen=True)
class LQRStabilizer:
    """The stabiliser from log-diagonal LQR weights ``log_q``, ``log_r`` on the model linearised upright."""

    def init(
        self, Q_diag: Sequence[float] | ArrayLike = (1.0, 1.0, 1.0, 1.0), R_diag: Sequence[float] | ArrayLike = (1.0,)
    ) -> dict:
        return {"log_q": jnp.log(jnp.asarray(Q_diag, dtype=float)), "log_r": jnp.log(jnp.asarray(R_diag, dtype=float))}

    def gain(self, params: Any, model: Any) -> jax.Array:
        A, B = linearize(model)
        return lqr(A, B, jnp.diag(jnp.exp(params["log_q"])), jnp.diag(jnp.exp(params["log_r"]))).K

    def physical(self, params: Any) -> dict:
        return {
            "Q_diag": np.exp(np.asarray(params["log_q"])).tolist(),
            "R_diag": np.exp(np.asarray(params["log_r"])).tolist(),
        }


def _keywords(obj: Any) -> set:
    return set(inspect.signature(obj.init).parameters)


@register_fields
@dataclasses.dataclass(frozen=True)
class SwingUpFamily(Family):
    r"""Pump + coast + capture + stabiliser for any cart-pole model, every parameter tunable.

    The controller is 003's supervisor (:class:`~pendjax.controllers.EnergySupervisor`):
    inside the capture angle the stabiliser, else coast (``u = 0``) when the
    pendulum energy exceeds ``E_coast``, else pump. Parameters: the pump's
    (:class:`EnergyPump` by default, or :class:`BangBangPump`, or a user's
    own), ``capture``, the capture angle in (0, π/2) (a sigmoid), ``coast``,
    ``E_coast`` in units of ``m g l`` (unconstrained; 0 is the upright's
    energy), and the stabiliser's (:class:`PoleStabilizer` by default, or
    :class:`LQRStabilizer`, or a user's own).

    Parameters
    ----------
    model : cart-pole model
        The controller's nominal model (the simulated plant may differ).
    limit : Saturation
        The actuator limit: its smooth form for gradients (e.g.
        ``SoftplusClip(0.45)``), its hard clip for validation.
    pump, stabilizer : objects
        Parts of the family's pytree: a user's part that holds numbers (as a
        registered pytree) has them traced, like the family's own.
    smoothing : Smooth
        The pump's signs at its sharpness, the supervisor's sigmoids at 2.5
        times it.
    """

    model: Any
    limit: Saturation
    pump: Any = EnergyPump()
    stabilizer: Any = PoleStabilizer()
    smoothing: Smooth = Smooth(20.0)
    name = "swing-up"

    def __post_init__(self) -> None:
        check_limit(self)
        check_smoothing(self)
        limit_u_max(self)
        _cartpole(self.model, "SwingUpFamily", energy=True)
        for part, needs in (("pump", ("init", "build", "physical")), ("stabilizer", ("init", "gain", "physical"))):
            obj = getattr(self, part)
            if isinstance(obj, str) or not all(callable(getattr(obj, n, None)) for n in needs):
                raise ValueError(
                    f"SwingUpFamily.{part} must be an object with {', '.join(needs)} "
                    f"({'EnergyPump(), BangBangPump()' if part == 'pump' else 'PoleStabilizer(), LQRStabilizer()'} "
                    f"or your own), got {obj!r}"
                )

    @property
    def mgl(self) -> float | jax.Array:
        return self.model.m * self.model.g * self.model.l

    def init(  # type: ignore[override]
        self, capture_angle: float = float(np.deg2rad(30.0)), E_coast: float = 0.0, **parts: Any
    ) -> dict:
        """From physical values: ``capture_angle`` (rad), ``E_coast`` (in units of m g l), and the pump's and the
        stabiliser's own keywords (e.g. ``k``, ``n`` and ``poles``; a keyword neither takes is an error)."""
        if not 0 < capture_angle < np.pi / 2:
            raise ValueError(f"capture_angle must be in (0, π/2) rad, got {capture_angle}")
        pump_kw, stab_kw = _keywords(self.pump), _keywords(self.stabilizer)
        unknown = sorted(set(parts) - pump_kw - stab_kw)
        if unknown:
            raise ValueError(
                f"SwingUpFamily.init: {unknown} are neither the pump's ({sorted(pump_kw)}) nor the "
                f"stabiliser's ({sorted(stab_kw)}) keywords"
            )
        params = {"capture": _logit(_scalar(capture_angle) / (jnp.pi / 2)), "coast": _scalar(E_coast)}
        params.update(self.pump.init(**{k: v for k, v in parts.items() if k in pump_kw}))
        params.update(self.stabilizer.init(**{k: v for k, v in parts.items() if k in stab_kw}))
        return params

    def gain(self, params: Any) -> jax.Array:
        return self.stabilizer.gain(params, self.model)

    def build_smooth(self, params: Any) -> EnergySupervisor:
        return EnergySupervisor(
            model=self.model,
            stabilizer=StateFeedback(K=self.gain(params)),
            pump=self.pump.build(params, self),
            capture_angle=_angle(params["capture"], jnp.pi / 2),
            E_coast=params["coast"] * self.mgl,
            energy_scale=0.05 * self.mgl,
            smoothing=sharper(self.smoothing, 2.5),
            saturation=self.limit,
        )

    def physical(self, params: Any) -> dict:
        out: dict[str, Any] = {
            "capture_angle_deg": float(np.rad2deg(_angle(params["capture"], np.pi / 2))),
            "E_coast_mgl": float(params["coast"]),
        }
        out.update(self.pump.physical(params))
        out.update(self.stabilizer.physical(params))
        out["K"] = np.asarray(self.gain(params))[0].tolist()
        return out


@register_fields
@dataclasses.dataclass(frozen=True)
class WheelSwingUpFamily(Family):
    r"""004's swing-up as one tunable family: up and down state feedback switched on the pendulum angle.

    The down controller, placed on the model linearised at the hanging
    equilibrium, is deliberately unstable (004: poles ``5 ± 8.65j, 5, 0``):
    it pumps the pendulum up until ``|θ_p| < θ_s``, where the stable up
    controller takes it. Parameters: the up poles (two real, one pair,
    stable), the down poles (two real, one pair, unconstrained: ``"free"``),
    and the switching angle θ_s in (0, π) (a sigmoid). ``limit``: the
    actuator limit (smooth form for gradients, hard clip for validation);
    ``smoothing``: the switch's sigmoid.
    """

    model: Any
    limit: Saturation
    smoothing: Smooth = Smooth(20.0)
    name = "wheel swing-up"

    def __post_init__(self) -> None:
        check_limit(self)
        check_smoothing(self)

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

    def build_smooth(self, params: Any) -> UpDownSwitch:
        K_up, K_down = self.gains(params)
        return UpDownSwitch(
            K_up=K_up,
            K_down=K_down,
            model=self.model,
            smoothing=self.smoothing,
            switch_angle=_angle(params["switch"], jnp.pi),
            saturation=self.limit,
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
