"""Tunable controller families: parameters ↔ a controller, smooth or hard.

The family protocol (any object with these; nothing needs to subclass
:class:`Family`):

* ``build(params, smooth) -> controller``: the controller, with smooth
  surrogates for gradients (``smooth=True``) or the real, hard elements;
* ``init(**classical) -> params`` (optional): parameters (a pytree whose
  floating-point arrays are what the optimiser updates) that reproduce a
  classical design;
* ``physical(params) -> dict`` (optional): the physical values, for reports.

A plain function ``params -> controller`` (or ``(params, smooth) ->
controller``) is a family too: :func:`as_family` wraps it.

A plain function of ``params`` alone serves for both: its hard controller
is :func:`~pendjax.actuators.harden` of what it returns, so smooth limits,
signs and switches made of :mod:`pendjax.actuators` objects become the hard
ones for validation.

pendjax's families: positivity is by ``exp`` of a log-parameter (so
multiplicative steps are natural for gains), poles by
:class:`~pendjax.design.PoleParametrization`, angles in (0, π/2) by a
scaled sigmoid. Each works on any plant of the kind it needs (any
single-input plant for poles, any plant for LQR, any cart-pole model for
the sliding mode and the energy swing-up) and builds what it needs from
that plant's own linearisation. Each takes its actuator limit as an object,
``limit=SoftplusClip(u_max)`` (any :class:`~pendjax.actuators.Saturation`;
``None``: no limit), the form its smooth controller uses; the hard
controller uses its :meth:`~pendjax.actuators.Saturation.hard` clip. The
families with switching laws also take ``smoothing=Smooth(sharpness)`` for
their signs and switches. A pendjax family builds its smooth controller
(:meth:`Family.build_smooth`) and the hard one is its
:func:`~pendjax.actuators.harden`: one code path, not two.
:class:`~pendjax.actuators.PolynomialClip` is the cheapest smooth limit,
but its slope is exactly 0 beyond ``u_max (1 + 3.70/sharpness)``, so a
start that saturates hard gets no gradient through the limit; the softplus
clip's is tiny but positive.
"""

from __future__ import annotations

import dataclasses
import inspect
from collections.abc import Callable, Sequence
from typing import Any, cast

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

from .._pytree import register_fields
from ..actuators import Clip, Saturation, Smooth, SoftplusClip, Surrogate, harden, sharpness_of, with_sharpness
from ..controllers import EnergySupervisor, EnergySwingUp, Sampled, SlidingMode, StateFeedback, TanhLayer
from ..design import PoleParametrization, acker, lqr
from ..linear import linearize
from ..plants.base import describe

__all__ = [
    "Family",
    "FunctionFamily",
    "as_family",
    "PolePlacementFamily",
    "LQRFamily",
    "SlidingModeFamily",
    "EnergyFamily",
    "FAMILIES",
]


def check_limit(family: Any) -> None:
    """Raise a ``ValueError`` naming ``family``'s ``limit`` unless it is a :class:`~pendjax.actuators.Saturation` or ``None``."""
    limit = getattr(family, "limit", None)
    if limit is not None and not isinstance(limit, Saturation):
        hint = " (a word is for a TOML file; in Python give SoftplusClip(u_max), PolynomialClip(u_max), ...)"
        raise ValueError(
            f"{type(family).__name__}.limit must be an actuator limit (a pendjax.actuators.Saturation: Clip, "
            f"SoftplusClip, PolynomialClip, ...) or None, got {limit!r}" + (hint if isinstance(limit, str) else "")
        )


def check_smoothing(family: Any) -> None:
    """Raise a ``ValueError`` naming ``family``'s ``smoothing`` unless it is a :class:`~pendjax.actuators.Smooth`."""
    smoothing = getattr(family, "smoothing", None)
    if not (
        isinstance(smoothing, Surrogate)
        and smoothing.is_smooth
        and all(callable(getattr(smoothing, m, None)) for m in ("sign", "step", "clip"))
    ):
        raise ValueError(
            f"{type(family).__name__}.smoothing must be a smooth surrogate with sign, step and clip "
            f"(pendjax.actuators.Smooth(sharpness), or your own; the hard ones are used for validation), got {smoothing!r}"
        )


def sharper(smoothing: Any, factor: float) -> Any:
    """``smoothing`` with its sharpness times ``factor`` (a supervisor's switches, sharper than its pump's signs)."""
    return with_sharpness(smoothing, factor * sharpness_of(smoothing))


def limit_u_max(family: Any) -> Any:
    """``family.limit.u_max``, raising a ``ValueError`` that names the family if it has no limit."""
    if getattr(family, "limit", None) is None:
        raise ValueError(f"{type(family).__name__} needs an actuator limit: give limit=SoftplusClip(u_max)")
    return family.limit.u_max


def _scalar(value):
    """A strongly typed float scalar. A weakly typed one (``jnp.asarray(1.0)``) would make every program
    compiled at a family's start differ from the one compiled at the optimiser's (strong) parameters."""
    return jnp.asarray(float(value), dtype=jnp.result_type(float))


def _logit(p):
    return jnp.log(p) - jnp.log1p(-p)


def _gain_rows(K):
    K = np.asarray(K)
    return K[0].tolist() if K.shape[0] == 1 else K.tolist()


@dataclasses.dataclass(frozen=True)
class Family:
    """Base class of pendjax's families; subclasses are frozen dataclasses of static settings."""

    name = "family"

    # Subclasses take their own classical keywords (a narrower signature: their overrides say so to mypy).
    def init(self, **classical: Any) -> Any:
        raise NotImplementedError(f"{type(self).__name__} has no classical starting point: give the start params")

    def build_smooth(self, params: Any) -> Any:
        """The controller with its smooth surrogates (for gradients)."""
        raise NotImplementedError(
            f"{type(self).__name__} defines neither build(params, smooth) nor build_smooth(params)"
        )

    def build(self, params: Any, smooth: bool) -> Any:
        """:meth:`build_smooth` if ``smooth``, else its :func:`~pendjax.actuators.harden` (the real controller)."""
        controller = self.build_smooth(params)
        return controller if smooth else harden(controller)

    def physical(self, params: Any) -> dict:
        return {}

    @property
    def sharpness(self) -> float | None:
        """The sharpness of the family's first smooth surrogate (:func:`~pendjax.actuators.sharpness_of`)."""
        return sharpness_of(self)


@register_fields(meta=("name",))
@dataclasses.dataclass(frozen=True)
class FunctionFamily(Family):
    """A family given as a function ``fn(params) -> controller`` or ``fn(params, smooth) -> controller``.

    Without a ``smooth`` argument ``fn(params)`` is the smooth controller and
    its :func:`~pendjax.actuators.harden` the hard one: limits, signs and
    switches made of :mod:`pendjax.actuators` objects become hard for
    validation; anything else in it (a neural policy's tanh) is kept.
    """

    fn: Callable
    name: str = "function"

    @property
    def takes_smooth(self) -> bool:
        try:
            params = inspect.signature(self.fn).parameters
        except (TypeError, ValueError):
            return False
        return (
            "smooth" in params
            or len(
                [
                    p
                    for p in params.values()
                    if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD) and p.default is p.empty
                ]
            )
            >= 2
        )

    def build(self, params: Any, smooth: bool) -> Any:
        if self.takes_smooth:
            return self.fn(params, smooth)
        controller = self.fn(params)
        return controller if smooth else harden(controller)


def as_family(obj: Any, name: str = "family") -> Any:
    """``obj`` if it follows the family protocol (has ``build``), a :class:`FunctionFamily` if it is callable."""
    if callable(getattr(obj, "build", None)):
        return obj
    if callable(obj):
        return FunctionFamily(obj, name=getattr(obj, "__name__", "function"))
    raise ValueError(
        f"{name} must be a controller family (an object with build(params, smooth) -> controller) "
        f"or a function params -> controller; got {type(obj).__name__}"
    )


def _single_input(model, family):
    info = describe(model, "model")
    if info.input_dim != 1:
        raise ValueError(
            f"{family}: pole placement needs a single-input plant; {info.name} has "
            f"{info.input_dim} inputs (use LQRFamily)"
        )
    return info


@register_fields(meta=("n_real", "n_pairs", "pole_kind"))
@dataclasses.dataclass(frozen=True)
class PolePlacementFamily(Family):
    """State feedback ``K = acker(A, B, poles)`` on the model linearised upright; poles stable by construction.

    For any single-input plant with ``n`` states: ``n_real`` real poles and
    ``n_pairs`` complex-conjugate pairs, ``n_real + 2 n_pairs = n``
    (``n_real`` defaults to what remains). ``pole_kind`` is the
    :class:`~pendjax.design.PoleParametrization` kind: ``"independent"``
    (each pole its own parameter; poles that start equal get equal gradients
    and stay equal) or ``"ordered"`` (real poles by their gaps, so descent
    can spread them; the start must have distinct real poles). ``limit``:
    the actuator limit (a :class:`~pendjax.actuators.Saturation`, e.g.
    ``SoftplusClip(0.45)``; ``None``: unlimited).
    """

    model: Any
    limit: Saturation | None = None
    n_real: int | None = None
    n_pairs: int = 0
    pole_kind: str = "independent"
    name = "poles"

    def __post_init__(self) -> None:
        check_limit(self)
        info = _single_input(self.model, "PolePlacementFamily")
        n_real = info.state_dim - 2 * self.n_pairs if self.n_real is None else self.n_real
        if n_real < 0 or n_real + 2 * self.n_pairs != info.state_dim:
            raise ValueError(
                f"PolePlacementFamily: {n_real} real poles and {self.n_pairs} pairs do not make the "
                f"{info.state_dim} poles of {info.name}"
            )
        object.__setattr__(self, "n_real", n_real)

    @property
    def parametrization(self) -> PoleParametrization:
        # __post_init__ has set n_real (None: what remains of the states).
        return PoleParametrization(cast(int, self.n_real), self.n_pairs, kind=self.pole_kind)

    def init(  # type: ignore[override]
        self, poles: Sequence[float] | np.ndarray | None = None, pairs: Sequence[Sequence[float]] = ()
    ) -> dict:
        """From real ``poles`` and conjugate ``pairs`` given as ``[re, im]`` (``im > 0``)."""
        if poles is None:
            raise ValueError(f"poles: give the {self.n_real} real starting poles (and {self.n_pairs} pairs)")
        upper = [complex(re, im) for re, im in pairs]
        allp = np.concatenate([np.asarray(poles, dtype=complex), upper, np.conj(upper)])
        if len(poles) != self.n_real or len(upper) != self.n_pairs:
            raise ValueError(
                f"poles: expected {self.n_real} real poles and {self.n_pairs} pairs, got {len(poles)} and {len(upper)}"
            )
        if np.any(allp.real >= 0):
            raise ValueError(f"poles: every pole must be stable (real part < 0), got {allp.tolist()}")
        return {"theta": self.parametrization.from_poles(allp)}

    def gain(self, params: Any) -> jax.Array:
        A, B = linearize(self.model)
        return acker(A, B, self.parametrization.to_poles(params["theta"]))

    def build_smooth(self, params: Any) -> StateFeedback:
        return StateFeedback(K=self.gain(params), saturation=self.limit)

    def physical(self, params: Any) -> dict:
        poles = np.asarray(self.parametrization.to_poles(params["theta"]))
        return {
            "poles": [complex(p) if abs(p.imag) > 0 else float(p.real) for p in poles],
            "K": _gain_rows(self.gain(params)),
        }


@register_fields
@dataclasses.dataclass(frozen=True)
class LQRFamily(Family):
    """State feedback from ``lqr(A, B, diag(e^q), diag(e^r))``: log-diagonal weights, implicit gradients.

    Any plant, any number of inputs: ``log_q`` has one entry per state,
    ``log_r`` one per input. ``limit``: the actuator limit, as for
    :class:`PolePlacementFamily`.
    """

    model: Any
    limit: Saturation | None = None
    name = "lqr"

    def __post_init__(self) -> None:
        check_limit(self)

    def init(self, Q_diag: ArrayLike | None = None, R_diag: ArrayLike | None = None) -> dict:  # type: ignore[override]
        """From diagonal weights (default: identities)."""
        info = describe(self.model, "model")
        Q_diag = np.ones(info.state_dim) if Q_diag is None else np.asarray(Q_diag, dtype=float)
        R_diag = np.ones(info.input_dim) if R_diag is None else np.asarray(R_diag, dtype=float)
        if Q_diag.shape != (info.state_dim,) or R_diag.shape != (info.input_dim,):
            raise ValueError(
                f"Q_diag needs {info.state_dim} entries and R_diag {info.input_dim} for {info.name}, "
                f"got {Q_diag.shape[0] if Q_diag.ndim else 1} and {R_diag.shape[0] if R_diag.ndim else 1}"
            )
        if np.any(Q_diag <= 0) or np.any(R_diag <= 0):
            raise ValueError(
                f"Q_diag and R_diag must be positive (they are tuned as logarithms), got "
                f"{Q_diag.tolist()} and {R_diag.tolist()}"
            )
        return {"log_q": jnp.log(jnp.asarray(Q_diag)), "log_r": jnp.log(jnp.asarray(R_diag))}

    def gain(self, params: Any) -> jax.Array:
        A, B = linearize(self.model)
        return lqr(A, B, jnp.diag(jnp.exp(params["log_q"])), jnp.diag(jnp.exp(params["log_r"]))).K

    def build_smooth(self, params: Any) -> StateFeedback:
        return StateFeedback(K=self.gain(params), saturation=self.limit)

    def physical(self, params: Any) -> dict:
        return {
            "Q_diag": np.exp(np.asarray(params["log_q"])).tolist(),
            "R_diag": np.exp(np.asarray(params["log_r"])).tolist(),
            "K": _gain_rows(self.gain(params)),
        }


def _cartpole(model, family, energy=False):
    info = describe(model, "model")
    if (
        info.state_dim != 4
        or info.input_dim != 1
        or info.angle_indices != (1,)
        or (energy and not callable(getattr(model, "pendulum_energy", None)))
    ):
        need = ", pendulum_energy(x)" if energy else ""
        raise ValueError(
            f"{family} needs a cart-pole model (state (x, θ, ẋ, θ̇), one input{need}); "
            f"got {info.name} with {info.state_dim} states and {info.input_dim} inputs"
        )
    return info


_SMC_FIELDS = ("lam", "beta", "K_theta", "K_x", "eps")


@register_fields(meta=("sampled_period",))
@dataclasses.dataclass(frozen=True)
class SlidingModeFamily(Family):
    """002's sliding mode on any cart-pole model, all of λ, β, K_θ, K_x, ε > 0 as log-parameters.

    Smooth: ``tanh(s/ε)`` switching (:class:`~pendjax.controllers.TanhLayer`)
    and the ``limit``; hard: the classical boundary layer ``sat(s/ε)`` and
    the hard clip. The equivalent control comes from the model's own
    dynamics. ``limit`` defaults to ``None`` (unlimited, as the document's
    law).
    """

    model: Any
    limit: Saturation | None = None
    sampled_period: float = 1e-3
    name = "smc"

    def __post_init__(self) -> None:
        check_limit(self)
        _cartpole(self.model, "SlidingModeFamily")

    def init(  # type: ignore[override]
        self, lam: float = 3.0, beta: float = 5.0, K_theta: float = 20.0, K_x: float = 0.5, eps: float = 0.7
    ) -> dict:
        values = dict(lam=lam, beta=beta, K_theta=K_theta, K_x=K_x, eps=eps)
        bad = [k for k, v in values.items() if not float(v) > 0]
        if bad:
            raise ValueError(f"{bad} must be positive (they are tuned as logarithms)")
        return {f"log_{k}": jnp.log(_scalar(v)) for k, v in values.items()}

    def build_smooth(self, params: Any) -> Sampled:
        # The dict holds the five gains only; mypy checks a ** dict against every other field too (bools, str).
        law = SlidingMode(
            model=self.model,
            switching=TanhLayer(),
            saturation=self.limit,
            **{k: jnp.exp(params[f"log_{k}"]) for k in _SMC_FIELDS},  # type: ignore[arg-type]
        )
        return Sampled(law, self.sampled_period)

    def physical(self, params: Any) -> dict:
        return {k: float(np.exp(np.asarray(params[f"log_{k}"]))) for k in _SMC_FIELDS}


def default_stabilizer(model: Any, u_max: float | None = None) -> StateFeedback:
    """LQR with ``Q = diag(1, 50, 1, 1)``, ``R = 1`` on ``model``'s own linearisation (003's preset, for any cart-pole)."""
    A, B = linearize(model)
    K = lqr(A, B, jnp.diag(jnp.array([1.0, 50.0, 1.0, 1.0])), jnp.eye(1)).K
    return StateFeedback(K=K, saturation=None if u_max is None else Clip(u_max))


@register_fields
@dataclasses.dataclass(frozen=True)
class EnergyFamily(Family):
    """003's supervisor on any cart-pole model: energy gain k > 0, acceleration limit n > 0, capture angle in (0, π/2).

    The stabiliser is fixed: by default :func:`default_stabilizer` built for
    *this* model. Smooth: the pump's tanh sign and smooth acceleration limit
    at ``smoothing``'s sharpness, the supervisor's sigmoids at 2.5 times it,
    and the ``limit``; hard: sign, switches and the hard clip.
    """

    model: Any
    stabilizer: Any = None
    limit: Saturation = SoftplusClip(1.0)
    k_x: float = 2.0
    k_v: float = 2.0
    smoothing: Smooth = Smooth(20.0)
    name = "energy"

    def __post_init__(self) -> None:
        check_limit(self)
        check_smoothing(self)
        _cartpole(self.model, "EnergyFamily", energy=True)
        if self.stabilizer is None:
            object.__setattr__(self, "stabilizer", default_stabilizer(self.model, limit_u_max(self)))

    def init(self, k: float = 50.0, n: float = 0.5, capture_angle: float = 0.35) -> dict:  # type: ignore[override]
        if not (float(k) > 0 and float(n) > 0 and 0 < float(capture_angle) < np.pi / 2):
            raise ValueError(
                f"need k > 0, n > 0 and 0 < capture_angle < π/2, got k={k}, n={n}, capture_angle={capture_angle}"
            )
        return {
            "log_k": jnp.log(_scalar(k)),
            "log_n": jnp.log(_scalar(n)),
            "capture": _logit(_scalar(capture_angle) / (jnp.pi / 2)),
        }

    def build_smooth(self, params: Any) -> EnergySupervisor:
        pump = EnergySwingUp(
            model=self.model,
            k=jnp.exp(params["log_k"]),
            n=jnp.exp(params["log_n"]),
            k_x=self.k_x,
            k_v=self.k_v,
            smoothing=self.smoothing,
        )
        return EnergySupervisor(
            model=self.model,
            stabilizer=self.stabilizer.replace(saturation=self.limit),
            pump=pump,
            capture_angle=jax.nn.sigmoid(params["capture"]) * jnp.pi / 2,
            smoothing=sharper(self.smoothing, 2.5),
            saturation=self.limit,
        )

    def physical(self, params: Any) -> dict:
        return {
            "k": float(np.exp(params["log_k"])),
            "n": float(np.exp(params["log_n"])),
            "capture_angle_deg": float(np.rad2deg(jax.nn.sigmoid(params["capture"]) * np.pi / 2)),
        }


#: The families a TuneConfig names; objects are the API, this table only serves the config adapter.
FAMILIES = {"poles": PolePlacementFamily, "lqr": LQRFamily, "smc": SlidingModeFamily, "energy": EnergyFamily}
