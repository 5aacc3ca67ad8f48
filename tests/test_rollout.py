"""The rollout's scan: each integration step appears once in the program, whatever save_every (issue 26, compile
time), with the same trajectory."""

import dataclasses
from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import pendjax as pj
from pendjax.controllers import presets
from pendjax.plants import CartPole, cartpole_000
from pendjax.signals import Zero
from pendjax.sim.integrators import RK4
from pendjax.sim.rollout import rollout


@pj.plant_dataclass
class _CountingPlant(CartPole):
    """The 000 cart-rod, counting how often its dynamics is traced."""

    traced: ClassVar[int] = 0

    def dynamics(self, x, u, disturbance=0.0):
        type(self).traced += 1
        return super().dynamics(x, u, disturbance)


@pytest.mark.parametrize("save_every", [1, 5, 60])
@pytest.mark.parametrize("sampled", [False, True])
def test_each_step_is_traced_once_and_records_the_first_input_of_each_interval(save_every, sampled):
    base = cartpole_000()
    ctrl = presets.pole_placement_000(-10.0)
    if sampled:
        ctrl = pj.Sampled(ctrl, 0.004)
    x0 = jnp.array([0.0, 0.3, 0.0, 0.0])

    plant = _CountingPlant(**{f.name: getattr(base, f.name) for f in dataclasses.fields(base) if f.init})
    _CountingPlant.traced = 0
    jax.make_jaxpr(
        lambda x: (
            rollout(
                plant, ctrl, x, Zero(), 0.0, dt=1e-3, n_steps=120, method=RK4(), checkpoint=False, save_every=save_every
            ).xs
        )
    )(x0)
    assert _CountingPlant.traced == 4  # one RK4 step, traced once (twice when the first step was peeled)
    traj = pj.simulate(plant, ctrl, x0, n_steps=120, save_every=save_every)
    full = pj.simulate(base, ctrl, x0, n_steps=120)
    np.testing.assert_allclose(traj.xs, full.xs[::save_every], rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(traj.us, full.us[::save_every], rtol=1e-13, atol=1e-15)
