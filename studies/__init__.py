"""Studies: one script per study, each with ``main(argv)``; run with ``pendjax study run NAME``.

This folder installs as ``pendjax.studies``.
"""

import importlib
from types import ModuleType

#: Study name -> (module, one-line description).
STUDIES = {
    "doc_000": (
        "pendjax.studies.doc_000",
        "000: the document's pole/bang-bang sweep under 0.45 N, then poles tuned per initial-angle range",
    ),
    "doc_002": (
        "pendjax.studies.doc_002",
        "002: sliding mode vs feedback linearisation, the ε trade-off, phase portraits, tuned λ/β/K/ε",
    ),
    "doc_003": (
        "pendjax.studies.doc_003",
        "003: energy swing-up over k and n, tuned gains, the handover, predictive control's sampling period",
    ),
    "doc_004": (
        "pendjax.studies.doc_004",
        "004: reaction wheel gains, observers, up/down switching and swing-up, robustness, tuned poles",
    ),
    "lqr_plants": (
        "pendjax.studies.lqr_plants",
        "LQR weights tuned on 000, 003 and 004 against hand-picked weights and pole placement, ±30 % plants",
    ),
    "double_pendulum": (
        "pendjax.studies.double_pendulum",
        "double inverted pendulum on a cart: LQR weights tuned against Bryson's rule and pole placement",
    ),
    "neural_policy": (
        "pendjax.studies.neural_policy",
        "000: an MLP policy (plain JAX) trained through tune, against the tuned LQR, held out under 0.45 N",
    ),
    "swing_up": (
        "pendjax.studies.swing_up",
        "swing-up and catch tuned: the 000 rod (gradient health, remedies vs zeroth order), 003, 004",
    ),
    "robustness": (
        "pendjax.studies.robustness",
        "000 push margins, a 004-style robustness table and a basin map, by vectorised bisection",
    ),
    "zoo": (
        "pendjax.studies.zoo",
        "plant zoo: the default LQR and pole tuning on every shipped plant and users' (--with)",
    ),
}


def load(name: str) -> ModuleType:
    """Import a study module by name; unknown names raise ``ValueError`` listing the known ones."""
    try:
        module, _ = STUDIES[name]
    except KeyError:
        raise ValueError(f"unknown study {name!r}; known: {sorted(STUDIES)}") from None
    return importlib.import_module(module)
