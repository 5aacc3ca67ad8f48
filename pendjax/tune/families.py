"""Tunable controller families: unconstrained parameters ↔ a controller, smooth or hard.

A family is a static description (hashable: it is part of the jit key) with

* ``init(**classical) -> params``: unconstrained parameters (a dict of
  arrays) that reproduce a classical design;
* ``build(params, smooth) -> Controller``: the controller, with smooth
  surrogates for gradients (``smooth=True``) or the real, hard elements;
* ``physical(params) -> dict``: the physical values, for reports.

Positivity is by ``exp`` of a log-parameter (so multiplicative steps are
natural for gains), poles by :class:`~pendjax.design.PoleParametrization`,
angles in (0, π) by a scaled sigmoid.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ..actuators import Saturation
from ..controllers import EnergySupervisor, EnergySwingUp, SlidingMode, StateFeedback
from ..design import PoleParametrization, acker, lqr
from ..linear import linearize

__all__ = ["Family", "PolePlacementFamily", "LQRFamily", "SlidingModeFamily", "EnergyFamily", "FAMILIES"]


def _saturation(u_max, smooth, sharpness):
    return Saturation(u_max, "softplus", sharpness) if smooth else Saturation(u_max)


def _logit(p):
    return jnp.log(p) - jnp.log1p(-p)


@dataclasses.dataclass(frozen=True)
class Family:
    """Base class; subclasses are frozen dataclasses of static settings."""

    name = "family"

    def init(self, **classical) -> dict:
        raise NotImplementedError

    def build(self, params: dict, smooth: bool):
        raise NotImplementedError

    def physical(self, params: dict) -> dict:
        raise NotImplementedError


@dataclasses.dataclass(frozen=True)
class PolePlacementFamily(Family):
    """State feedback ``K = acker(A, B, poles)`` on the model linearised upright; poles stable by construction."""

    model: Any
    u_max: float
    n_real: int = 4
    n_pairs: int = 0
    sharpness: float = 20.0
    name = "poles"

    @property
    def parametrization(self):
        return PoleParametrization(self.n_real, self.n_pairs)

    def init(self, poles=(-1.0, -1.0, -1.0, -1.0), pairs=()) -> dict:
        """From real ``poles`` and conjugate ``pairs`` given as ``[re, im]`` (``im > 0``)."""
        pairs = [complex(re, im) for re, im in pairs]
        allp = np.concatenate([np.asarray(poles, dtype=complex), pairs, np.conj(pairs)])
        if len(poles) != self.n_real or len(pairs) != self.n_pairs:
            raise ValueError(f"poles: expected {self.n_real} real poles and {self.n_pairs} pairs, "
                             f"got {len(poles)} and {len(pairs)}")
        if np.any(allp.real >= 0):
            raise ValueError(f"poles: every pole must be stable (real part < 0), got {allp.tolist()}")
        return {"theta": self.parametrization.from_poles(allp)}

    def gain(self, params):
        A, B = linearize(self.model)
        return acker(A, B, self.parametrization.to_poles(params["theta"]))

    def build(self, params, smooth):
        return StateFeedback(K=self.gain(params), saturation=_saturation(self.u_max, smooth, self.sharpness))

    def physical(self, params):
        poles = np.asarray(self.parametrization.to_poles(params["theta"]))
        return {"poles": [complex(p) if abs(p.imag) > 0 else float(p.real) for p in poles],
                "K": np.asarray(self.gain(params))[0].tolist()}


@dataclasses.dataclass(frozen=True)
class LQRFamily(Family):
    """State feedback from ``lqr(A, B, diag(e^q), diag(e^r))``: log-diagonal weights, implicit gradients."""

    model: Any
    u_max: float
    sharpness: float = 20.0
    name = "lqr"

    def init(self, Q_diag=(1.0, 1.0, 1.0, 1.0), R_diag=(1.0,)) -> dict:
        return {"log_q": jnp.log(jnp.asarray(Q_diag, dtype=float)), "log_r": jnp.log(jnp.asarray(R_diag, dtype=float))}

    def gain(self, params):
        A, B = linearize(self.model)
        return lqr(A, B, jnp.diag(jnp.exp(params["log_q"])), jnp.diag(jnp.exp(params["log_r"]))).K

    def build(self, params, smooth):
        return StateFeedback(K=self.gain(params), saturation=_saturation(self.u_max, smooth, self.sharpness))

    def physical(self, params):
        return {"Q_diag": np.exp(np.asarray(params["log_q"])).tolist(),
                "R_diag": np.exp(np.asarray(params["log_r"])).tolist(),
                "K": np.asarray(self.gain(params))[0].tolist()}


_SMC_FIELDS = ("lam", "beta", "K_theta", "K_x", "eps")


@dataclasses.dataclass(frozen=True)
class SlidingModeFamily(Family):
    """002's sliding mode, all of λ, β, K_θ, K_x, ε > 0 as log-parameters.

    Smooth: ``tanh(s/ε)`` switching and a softplus actuator limit; hard: the
    classical boundary layer ``sat(s/ε)`` and the hard limit.
    """

    model: Any
    u_max: float = 1e9
    sampled_period: float = 1e-3
    sharpness: float = 20.0
    name = "smc"

    def init(self, lam=3.0, beta=5.0, K_theta=20.0, K_x=0.5, eps=0.7) -> dict:
        values = dict(lam=lam, beta=beta, K_theta=K_theta, K_x=K_x, eps=eps)
        return {f"log_{k}": jnp.log(jnp.asarray(float(v))) for k, v in values.items()}

    def build(self, params, smooth):
        from ..controllers import Sampled

        law = SlidingMode(model=self.model, switching="tanh" if smooth else "sat",
                          saturation=_saturation(self.u_max, smooth, self.sharpness),
                          **{k: jnp.exp(params[f"log_{k}"]) for k in _SMC_FIELDS})
        return Sampled(law, self.sampled_period)

    def physical(self, params):
        return {k: float(np.exp(np.asarray(params[f"log_{k}"]))) for k in _SMC_FIELDS}


@dataclasses.dataclass(frozen=True)
class EnergyFamily(Family):
    """003's supervisor: energy gain k > 0, acceleration limit n > 0, capture angle in (0, π/2).

    The stabiliser is fixed (the preset LQR); smooth: tanh sign, softplus
    limits and sigmoid blends with ``sharpness``; hard: sign and switches.
    """

    model: Any
    stabilizer: Any
    u_max: float = 1.0
    k_x: float = 2.0
    k_v: float = 2.0
    sharpness: float = 20.0
    name = "energy"

    def init(self, k=50.0, n=0.5, capture_angle=0.35) -> dict:
        return {"log_k": jnp.log(jnp.asarray(float(k))), "log_n": jnp.log(jnp.asarray(float(n))),
                "capture": _logit(jnp.asarray(float(capture_angle)) / (jnp.pi / 2))}

    def build(self, params, smooth):
        pump = EnergySwingUp(model=self.model, k=jnp.exp(params["log_k"]), n=jnp.exp(params["log_n"]),
                             k_x=self.k_x, k_v=self.k_v, smooth=smooth, sharpness=self.sharpness)
        stabilizer = self.stabilizer.replace(saturation=_saturation(self.u_max, smooth, self.sharpness))
        return EnergySupervisor(model=self.model, stabilizer=stabilizer, pump=pump,
                                capture_angle=jax.nn.sigmoid(params["capture"]) * jnp.pi / 2, smooth=smooth,
                                sharpness=self.sharpness * 2.5, saturation=_saturation(self.u_max, smooth, self.sharpness))

    def physical(self, params):
        return {"k": float(np.exp(params["log_k"])), "n": float(np.exp(params["log_n"])),
                "capture_angle_deg": float(np.rad2deg(jax.nn.sigmoid(params["capture"]) * np.pi / 2))}


FAMILIES = {"poles": PolePlacementFamily, "lqr": LQRFamily, "smc": SlidingModeFamily, "energy": EnergyFamily}
