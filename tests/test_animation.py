"""Animations and saved trajectories: round trip, frames, clear errors, the CLI."""

import contextlib
import io

import jax.numpy as jnp
import numpy as np
import pytest
from PIL import Image

import pendjax as pj
from pendjax.animation import animate, load_trajectory, save_trajectory
from pendjax.cli import main
from pendjax.controllers import presets
from pendjax.plants import cartpole_000, reaction_wheel_004


@pytest.fixture(scope="module")
def rollouts():
    cart = cartpole_000()
    wheel = reaction_wheel_004()
    a = pj.simulate(cart, presets.pole_placement_000(-10.0), jnp.array([0.0, 0.4, 0.0, 0.0]), duration=1.0)
    b = pj.simulate(wheel, presets.up_controller_004(), jnp.array([0.2, 0.0, 0.0, 0.0]), duration=0.5)
    return (a, cart), (b, wheel)


def test_saved_trajectory_round_trips_with_its_plant(tmp_path, rollouts):
    for traj, plant in rollouts:
        path = save_trajectory(tmp_path / f"{type(plant).__name__}.npz", traj, plant, "a label")
        back, plant_back, label = load_trajectory(path)
        assert label == "a label" and type(plant_back) is type(plant)
        for name in ("ts", "xs", "us"):
            np.testing.assert_array_equal(getattr(back, name), np.asarray(getattr(traj, name)))
        # The plant comes back with the same parameters: the same dynamics.
        x, u = traj.xs[3], traj.us[3]
        np.testing.assert_array_equal(plant_back.dynamics(x, u), plant.dynamics(x, u))


def test_gif_has_one_frame_per_time_step_of_the_film(tmp_path, rollouts):
    (a, cart), (b, wheel) = rollouts
    path = animate([a, b], [cart, wheel], ["cart", "wheel"], tmp_path / "x.gif", fps=10, speed=1.0, title="t")
    with Image.open(path) as gif:
        # 1.0 s of the longest rollout at 10 frames per second: frames at 0, 0.1, ..., 1.0.
        assert gif.n_frames == 11
        assert gif.size[0] > gif.size[1]  # side by side


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(path="x.png"), "must end in .gif"),
        (dict(labels=["only one"]), "one plant and one label per trajectory"),
        (dict(fps=0), "fps must be a positive integer"),
        (dict(speed=-1.0), "speed must be positive"),
    ],
)
def test_bad_animation_arguments_raise(tmp_path, rollouts, kwargs, match):
    (a, cart), _ = rollouts
    args = dict(trajectories=[a, a], plants=cart, labels=["1", "2"], path=tmp_path / "x.gif")
    args.update({k: (tmp_path / v if k == "path" else v) for k, v in kwargs.items()})
    with pytest.raises(ValueError, match=match):
        animate(**args)


def test_a_batched_trajectory_is_refused_with_a_hint(tmp_path, rollouts):
    (a, cart), _ = rollouts
    batched = pj.stack([a, a])
    with pytest.raises(ValueError, match="index a batch first"):
        animate([batched], cart, ["b"], tmp_path / "x.gif")


def test_cli_animate_renders_saved_files_and_reports_missing_ones(tmp_path, rollouts):
    (a, cart), (b, wheel) = rollouts
    f1 = save_trajectory(tmp_path / "a.npz", a, cart, "cart")
    f2 = save_trajectory(tmp_path / "b.npz", b, wheel, "wheel")
    with contextlib.redirect_stdout(io.StringIO()):
        assert main(["animate", str(f1), str(f2), "--out", str(tmp_path / "c.gif"), "--fps", "5"]) == 0
    with Image.open(tmp_path / "c.gif") as gif:
        assert gif.n_frames == 6
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        assert main(["animate", str(tmp_path / "missing.npz")]) == 2
    assert "no such file" in err.getvalue()
