"""The classical designs of the source documents, with their numbers.

Every preset carries the nominal model it was designed on (the document's
plant preset); simulate it on any plant to study model mismatch.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from jax.typing import ArrayLike

from ..actuators import Clip, Hard, Smooth, SoftplusClip
from ..linear import linearize
from ..plants import FRAME_004, cartpole_000, cartpole_002, cartpole_003, reaction_wheel_004
from ..plants.reaction_wheel import THETA_P, THETA_R
from ._model import BoundaryLayer
from .cartpole_laws import FeedbackLinearization, SlidingMode
from .hybrid import AngleSwitch, EnergySupervisor
from .observer_feedback import ObserverFeedback
from .predictive import PredictiveControl
from .reaction_wheel import UpDownSwitch
from .state_feedback import StateFeedback
from .swing_up import BangBang, EnergySwingUp

__all__ = [
    "POLES_000",
    "U_MAX_000",
    "pole_placement_000",
    "hybrid_000",
    "smc_002",
    "fl_002",
    "lqr_003",
    "energy_swing_up_003",
    "predictive_003",
    "K_UP_004",
    "K_DOWN_004",
    "K_SWING_004",
    "POLES_004",
    "OBSERVER_POLES_004",
    "up_controller_004",
    "switching_004",
    "swing_up_004",
    "observer_feedback_004",
]

#: 000's pole sweep; each design puts all four poles at one of these.
POLES_000 = (-1.0, -5.0, -10.0, -12.0, -15.0, -18.0, -20.0)
#: 000's force limit, N.
U_MAX_000 = 0.45


def pole_placement_000(pole: float = -10.0, spread: bool = False, saturation: bool = True) -> StateFeedback:
    """000's state feedback with all four poles at ``pole``.

    The document spreads the poles by 0.002 (``pole, pole - 0.002, ...``)
    because MATLAB's ``place`` refuses repeats; ``spread=False`` (default)
    places the exact repeat, which pendjax's Ackermann placement allows.
    """
    from ..design import place

    model = cartpole_000()
    # The closed-form linearisation (equal to linearize's jacfwd to rounding): no eager trace on a first call.
    A, B = model.linear_model()
    poles = [pole - 0.002 * i for i in range(4)] if spread else [pole] * 4
    return StateFeedback(K=place(A, B, poles), saturation=Clip(U_MAX_000) if saturation else None)


def hybrid_000(pole: float = -10.0, theta_s_deg: float = 30.0, smooth: bool = False) -> AngleSwitch:
    """000's controller: bang-bang swing-up outside ±30°, pole placement inside, all under 0.45 N.

    ``smooth=True``: the same law with smooth surrogates for gradients (a
    tanh sign at sharpness 20 s/rad, a sigmoid switch at 50, the softplus
    clip at 20); :func:`~pendjax.actuators.harden` of it is the hard law.
    """
    return AngleSwitch(
        stabilizer=pole_placement_000(pole, saturation=False),
        swing_up=BangBang(U_MAX_000, smoothing=Smooth(20.0) if smooth else Hard()),
        theta_s=float(np.deg2rad(theta_s_deg)),
        smoothing=Smooth(50.0) if smooth else Hard(),
        saturation=SoftplusClip(U_MAX_000, 20.0) if smooth else Clip(U_MAX_000),
    )


def smc_002(
    switching: Callable[[Any, Any], Any] | None = None,
    eps: float = 0.7,
    reference: Callable[[Any], Any] | None = None,
    cart_loop: bool = True,
    feedforward: bool = True,
) -> SlidingMode:
    """002's sliding mode: λ = 3, β = 5, ε = 0.7 (switching gains K_θ = 20, K_x = 0.5, see :class:`SlidingMode`).

    ``cart_loop=False`` drops the cart law, as in the document's
    reference-tracking experiment, where holding a tilted pendulum needs a
    steadily accelerating cart. ``switching``: the boundary layer
    ``sat(s/ε)`` by default (:class:`~pendjax.controllers.BoundaryLayer`).
    """
    return SlidingMode(
        model=cartpole_002(),
        lam=3.0,
        beta=5.0,
        K_theta=20.0,
        K_x=0.5,
        eps=eps,
        switching=BoundaryLayer() if switching is None else switching,
        reference=reference,
        cart_loop=cart_loop,
        feedforward=feedforward,
    )


def fl_002(
    reference: Callable[[Any], Any] | None = None, cart_loop: bool = True, feedforward: bool = True
) -> FeedbackLinearization:
    """002's feedback linearisation, K1 = K2 = 20 (cart loop K3 = 0.6, K4 = 1.9, see :class:`FeedbackLinearization`)."""
    return FeedbackLinearization(
        model=cartpole_002(),
        K1=20.0,
        K2=20.0,
        K3=0.6 if cart_loop else 0.0,
        K4=1.9 if cart_loop else 0.0,
        reference=reference,
        feedforward=feedforward,
    )


def lqr_003(u_max: float = 1.0) -> StateFeedback:
    """A stabiliser for the 003 rig (the document uses a PID it does not specify): LQR on the motor command.

    ``Q = diag(1, 50, 1, 1)``, ``R = 1``, saturated at ``|u| ≤ u_max``.
    """
    from ..design import lqr

    model = cartpole_003()
    A, B = linearize(model)
    K = lqr(A, B, np.diag([1.0, 50.0, 1.0, 1.0]), np.eye(1)).K
    return StateFeedback(K=K, saturation=Clip(u_max))


def energy_swing_up_003(
    k: float = 50.0, n: float = 0.5, capture_deg: float = 20.0, u_max: float = 1.0, smooth: bool = False
) -> EnergySupervisor:
    """003's supervisor: Åström–Furuta pumping (eq. 9), coasting once E ≥ 0, LQR capture within ±20°.

    The motor command is limited to ``|u| ≤ u_max`` (1 by default: 11.8 N at
    rest). The pump carries cart-centring terms ``k_x = k_v = 2`` (003's eq.
    13): without them the cart drifts metres while pumping and the saturated
    stabiliser, pulling it back, drops the pendulum at capture.
    ``smooth=True``: smooth surrogates for gradients (the pump at sharpness
    20, the supervisor's sigmoids at 50, the softplus clip at 20).
    """
    model = cartpole_003()
    return EnergySupervisor(
        model=model,
        stabilizer=lqr_003(u_max),
        pump=EnergySwingUp(model=model, k=k, n=n, k_x=2.0, k_v=2.0, smoothing=Smooth(20.0) if smooth else Hard()),
        capture_angle=float(np.deg2rad(capture_deg)),
        smoothing=Smooth(50.0) if smooth else Hard(),
        saturation=SoftplusClip(u_max, 20.0) if smooth else Clip(u_max),
    )


def predictive_003(period: float = 0.01, horizon: int = 20, lam: float = 0.1) -> PredictiveControl:
    """003's predictive controller on the linearised pendulum (its N and λ are not given)."""
    return PredictiveControl(model=cartpole_003(), lam=lam, period=period, horizon=horizon)


#: 004's printed gains, in the document's order (θ_p, θ̇_p, θ_r, θ̇_r).
K_UP_004 = (-218.8401, -19.2190, 0.0, -0.0308)
K_DOWN_004 = (-58.0622, -7.6776, 0.0, 0.0308)
#: The unstable down controller of its swing-up (poles 5 ± 8.65j, 5, 0).
K_SWING_004 = (-91.8208, 9.0386, 0.0, -0.0438)
POLES_004 = (-3.9 + 8.65j, -3.9 - 8.65j, -3.9, 0.0)
OBSERVER_POLES_004 = (-39 + 8.65j, -39 - 8.65j, -39.0, -40.0)


def _ours(K_doc):
    return FRAME_004.gain_from_doc(np.asarray(K_doc)[None, :])


def up_controller_004() -> StateFeedback:
    """004's upright state feedback (its printed K)."""
    return StateFeedback(K=_ours(K_UP_004))


def switching_004(compensate_friction: bool = False) -> UpDownSwitch:
    """004's up/down switching on cos θ_p with the printed up and down gains."""
    return UpDownSwitch(
        K_up=_ours(K_UP_004),
        K_down=_ours(K_DOWN_004),
        model=reaction_wheel_004(),
        compensate_friction=compensate_friction,
    )


def swing_up_004(compensate_friction: bool = False) -> UpDownSwitch:
    """004's swing-up: the unstable down controller below the horizontal, the up controller above."""
    return UpDownSwitch(
        K_up=_ours(K_UP_004),
        K_down=_ours(K_SWING_004),
        model=reaction_wheel_004(),
        compensate_friction=compensate_friction,
    )


def observer_feedback_004(decoupled: bool = False, x_hat0: ArrayLike | None = None) -> ObserverFeedback:
    """004's observer-based loop from y = (θ_p, θ_r), observer poles (-39 ± 8.65j, -39, -40).

    ``decoupled=True``: one 2-state observer per output (pendulum from θ_p,
    wheel from θ_r), the document's block-diagonal design, by pendjax's
    differentiable placement. Else the full 4-state design computed as the
    document computes it, MATLAB-style robust ``place`` on the dual
    (python-control's, evaluated once here): the rank-one
    :func:`~pendjax.design.observer_gain_dyadic` places the same poles but
    with gains near 5e4, which amplify the unmodelled bearing friction until
    the loop diverges.
    """
    import control

    from ..design import block_observer_gain

    model = reaction_wheel_004(viscous=0.0, coulomb=0.0)
    A, B = linearize(model)
    C = np.zeros((2, 4))
    C[0, THETA_P] = C[1, THETA_R] = 1.0
    poles = np.array(OBSERVER_POLES_004)
    if decoupled:
        L = block_observer_gain(A, C, blocks=[(0, 2), (1, 3)], poles_per_block=[poles[:2], poles[2:]])
    else:
        L = control.place(np.asarray(A).T, C.T, poles).T
    return ObserverFeedback(K=_ours(K_UP_004), L=L, A=A, B=B, C=C, x_hat0=x_hat0, wrap=(0,))
