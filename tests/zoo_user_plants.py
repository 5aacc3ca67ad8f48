"""Users' plants for the plant zoo (``pendjax study run zoo --with tests/zoo_user_plants.py:zoo_entries``).

The plants are written without pendjax (``user_plants.py``, ``user_rig.py``
beside this file); only the entries' wrapper comes from the study. Build
them after float64 is switched on (the study's ``main`` and the tests do).
"""

from __future__ import annotations

import numpy as np

from pendjax.studies.zoo import ZooEntry


def zoo_entries() -> list:
    """The user QUBE (5 V, α ±20°), gym's CartPole (±10 N, θ ±0.2 rad), the motor pendulum (0.4 N m, θ ±20°)."""
    from user_plants import GymCartPole, UserQube
    from user_rig import MotorPendulum

    deg = float(np.deg2rad(20.0))
    return [
        ZooEntry(
            "user QUBE (tests)",
            UserQube(),
            5.0,
            (0.0, deg, 0.0, 0.0),
            {},
            "tests/user_plants.py: the QUBE-Servo 2 written from Quanser's workbook, 5 V, α ±20°",
        ),
        ZooEntry(
            "gym CartPole (tests)",
            GymCartPole(),
            10.0,
            (0.0, 0.2, 0.0, 0.0),
            {},
            "tests/user_plants.py: gym's CartPole-v1 physics in continuous time, ±10 N, θ ±0.2 rad",
        ),
        ZooEntry(
            "motor pendulum (tests)",
            MotorPendulum(),
            0.4,
            (deg, 0.0),
            {},
            "tests/user_rig.py: a pendulum on a motor shaft, 0.4 N m, θ ±20°",
        ),
    ]
