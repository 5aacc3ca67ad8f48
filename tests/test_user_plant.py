"""A user's own plant class gets the whole workbench: pytree in one line, clear warnings and errors, every module
after ``import pendjax``, saved trajectories that load and animate again, and the CLI naming what it wrote.

The user's plant is ``tests/user_rig.py``'s MotorPendulum (registered by hand, no pendjax import) or a class
written here.
"""

import contextlib
import io
import json
import os
import subprocess
import sys
import warnings
from collections.abc import Callable
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from PIL import Image

import pendjax as pj
from pendjax.animation import animate, load_trajectory, save_trajectory
from pendjax.cli import main
from pendjax.plants import NotAPytreeWarning, describe, plant_dataclass
from pendjax.plants import base as plants_base

TESTS = Path(__file__).resolve().parent
sys.path.insert(0, str(TESTS))
import user_rig  # noqa: E402

#: A fresh process sees only the CPU, on one device, and finds user_rig.
ENV = dict(
    os.environ,
    JAX_PLATFORMS="cpu",
    PENDJAX_HOST_DEVICES="1",
    PYTHONPATH=os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep),
)


def _rod_class():
    """A plain class, made a plant pytree by the decorator (a fresh class per call: the warning is per class)."""

    @plant_dataclass
    class Rod:
        g: float = 9.81
        l: float = 0.5
        mode: str = "plain"
        smooth: bool = False
        squash: Callable = jnp.tanh
        state_dim: int = 2  # a protocol field: static whatever its annotation says
        input_dim = 1
        angle_indices = (0,)

        def dynamics(self, x, u, disturbance=0.0):
            u = self.squash(u[0]) if self.smooth else u[0]
            return jnp.stack([x[1], self.g / self.l * jnp.sin(x[0]) + u + disturbance])

    return Rod


def _plain_class():
    class Plain:
        state_dim, input_dim, angle_indices = 2, 1, (0,)

        def __init__(self, g=9.81):
            self.g = g

        def dynamics(self, x, u, disturbance=0.0):
            return jnp.stack([x[1], self.g * jnp.sin(x[0]) + u[0] + disturbance])

    return Plain


# ------------------------------------------------------------------ 1. a pytree in one line


def test_plant_dataclass_makes_numbers_leaves_and_the_rest_static():
    Rod = _rod_class()
    rod = Rod()
    assert jax.tree.leaves(rod) == [9.81, 0.5]
    assert rod.replace(l=1.0).l == 1.0 and rod.l == 0.5  # frozen, with a replace
    with pytest.raises(AttributeError):
        rod.l = 2.0
    assert pj.plant_dataclass is plant_dataclass
    # A class that is already a dataclass keeps its options; a replace of its own is kept.
    import dataclasses

    @plant_dataclass(static=("b",))
    @dataclasses.dataclass(frozen=True)
    class Own:
        a: float = 1.0
        b: float = 2.0

        def replace(self, **kw):
            return "own"

    assert jax.tree.leaves(Own()) == [1.0] and Own().replace() == "own"
    with pytest.raises(ValueError, match=r"static: .* has no field\(s\) \['c'\]"):
        plant_dataclass(static=("c",))(type("C", (), {"__annotations__": {"a": float}, "a": 1.0}))


def test_a_decorated_plant_is_differentiated_and_batched():
    Rod = _rod_class()
    law = pj.StateFeedback(K=jnp.array([[20.0, 4.0]]))
    x0 = jnp.array([0.2, 0.0])

    def cost(length):
        return jnp.sum(pj.simulate(Rod(l=length), law, x0, n_steps=50, dt=0.01).xs[:, 0] ** 2)

    assert np.isfinite(float(jax.grad(cost)(0.5))) and float(jax.grad(cost)(0.5)) != 0.0
    rods = pj.stack([Rod(l=0.5), Rod(l=1.0)])
    traj = pj.simulate_batch(rods, law, x0, plant_axis=0, x0_axis=None, n_steps=50, dt=0.01)
    assert traj.xs.shape == (2, 51, 2)
    assert not np.allclose(traj.xs[0], traj.xs[1])  # each member its own length


# ------------------------------------------------------------------ 2. a plant that is not a pytree


def test_describe_warns_once_per_class_what_will_not_work_and_how_to_fix_it():
    Plain = _plain_class()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for _ in range(3):
            describe(Plain())
    messages = [str(w.message) for w in caught if issubclass(w.category, NotAPytreeWarning)]
    assert len(messages) == 1, messages
    for words in (
        "Plain is not a registered JAX pytree",
        "Problem(plants=...)",
        "RelativeSpread",
        "monte_carlo",
        "gradients with respect to its parameters",
        "simulate_batch",
        "@pendjax.plant_dataclass",
    ):
        assert words in messages[0], (words, messages[0])
    assert issubclass(NotAPytreeWarning, UserWarning)

    @jax.tree_util.register_static
    class AllStatic(Plain):
        pass

    with pytest.warns(NotAPytreeWarning, match="without a numeric leaf"):
        describe(AllStatic())


def test_pendjax_plants_and_the_suites_user_plants_do_not_warn():
    plants = [factory() for factory in pj.plants.PRESETS.values()]
    plants += [pj.LinearPlant(A=np.eye(2), B=np.ones((2, 1))), user_rig.MotorPendulum(), _rod_class()()]
    for plant in plants:
        plants_base._PYTREE_CHECKED.discard(type(plant))  # checked afresh, whatever ran before in this process
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always", NotAPytreeWarning)
        for plant in plants:
            describe(plant)
    assert [str(w.message) for w in seen if issubclass(w.category, NotAPytreeWarning)] == []


def test_batching_a_plant_that_is_not_a_pytree_names_its_class_and_the_fix():
    Plain = _plain_class()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NotAPytreeWarning)
        with pytest.raises(
            ValueError,
            match=r"no batched leaf: .* plant \(.*Plain\) is not a registered JAX "
            r"pytree.*@pendjax\.plant_dataclass",
        ):
            pj.simulate_batch(
                Plain(jnp.array([9.0, 9.8])),
                pj.StateFeedback(K=jnp.array([[20.0, 4.0]])),
                jnp.zeros(2),
                plant_axis=0,
                x0_axis=None,
                n_steps=5,
            )


# ------------------------------------------------------------------ 5. batch-shape errors name the leaf


def test_batch_shape_errors_name_the_leaf_by_its_path_and_the_batch_size():
    plant = user_rig.MotorPendulum()
    with pytest.raises(
        ValueError,
        match=r"controller is batched along axis 0 but its leaf controller\.K has shape "
        r"\(\); expected an axis 0 of length 3 \(the batch size, from x0\)",
    ):
        pj.simulate_batch(plant, pj.StateFeedback(K=jnp.array(2.0)), jnp.zeros((3, 2)), controller_axis=0, n_steps=5)
    with pytest.raises(ValueError, match=r"must share one batch size, got 2 \(controller\.K\), 3 \(x0\)"):
        pj.simulate_batch(
            plant, pj.StateFeedback(K=jnp.zeros((2, 1, 2))), jnp.zeros((3, 2)), controller_axis=0, n_steps=5
        )
    with pytest.raises(ValueError, match=r"x0 is batched along axis 1 but its leaf x0 has shape \(2,\)"):
        pj.simulate_batch(plant, pj.StateFeedback(K=jnp.zeros((1, 2))), jnp.zeros(2), x0_axis=1, n_steps=5)


# ------------------------------------------------------------------ 3. every module after import pendjax


def test_every_module_is_an_attribute_after_import_pendjax_and_the_heavy_ones_load_lazily():
    code = (
        "import sys; import pendjax as pj\n"
        "lazy = ['pendjax.tune', 'pendjax.robust', 'pendjax.plots', 'pendjax.cli', 'pendjax.design']\n"
        "assert not [m for m in lazy if m in sys.modules], [m for m in lazy if m in sys.modules]\n"
        "assert {'design', 'tune', 'robust', 'metrics', 'plots'} <= set(dir(pj))\n"
        "pj.design.lqr; pj.tune.Problem; pj.robust.monte_carlo; pj.metrics; pj.storage.save_json; pj.plots\n"
        "pj.distributed; pj.animation.animate; pj.cli.main; pj.plant_dataclass\n"
        "try:\n    pj.no_such_thing\nexcept AttributeError as e:\n    print(e)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], env=ENV, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "module 'pendjax' has no attribute 'no_such_thing'" in done.stdout


# ------------------------------------------------------------------ 4. saved trajectories of any plant


@pytest.fixture(scope="module")
def motor_file(tmp_path_factory):
    plant = user_rig.MotorPendulum(m=0.25)
    traj = pj.simulate(plant, user_rig.PDLaw(2.0, 0.1), jnp.array([0.3, 0.0]), duration=0.5)
    path = save_trajectory(tmp_path_factory.mktemp("motor") / "motor.npz", traj, plant, "user PD")
    return path, traj, plant


def test_a_user_plant_trajectory_loads_back_and_animates(motor_file, tmp_path):
    path, traj, plant = motor_file
    meta = json.loads(str(np.load(path)["meta"]))
    assert meta["plant"]["class"] == "user_rig:MotorPendulum"
    back, plant_back, label = load_trajectory(path)
    assert type(plant_back) is user_rig.MotorPendulum and plant_back == plant and label == "user PD"
    np.testing.assert_array_equal(back.xs, np.asarray(traj.xs))
    # MotorPendulum has no sketch: its angle is drawn as a link, not to scale.
    gif = animate([back], plant_back, [label], tmp_path / "m.gif", fps=4)
    with Image.open(gif) as image:
        assert image.n_frames == 3  # 0.5 s at 4 frames per second: 0, 0.25, 0.5
    with contextlib.redirect_stdout(io.StringIO()) as out:
        assert main(["animate", str(path), "--out", str(tmp_path / "c.gif"), "--fps", "4"]) == 0
    assert f"wrote {tmp_path / 'c.gif'}" in out.getvalue()


def test_pendjax_animate_in_a_fresh_process_imports_the_recorded_module(motor_file, tmp_path):
    path, _, _ = motor_file
    done = subprocess.run(
        [sys.executable, "-m", "pendjax.cli", "animate", str(path), "--out", str(tmp_path / "fresh.gif"), "--fps", "2"],
        env=ENV,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    with Image.open(tmp_path / "fresh.gif") as image:
        assert image.n_frames == 2


def test_a_module_that_does_not_import_is_named_and_plant_type_fixes_it(motor_file, tmp_path):
    path, traj, _ = motor_file
    with np.load(path) as f:
        meta = json.loads(str(f["meta"]))
        arrays = {k: f[k] for k in ("ts", "xs", "us")}
    meta["plant"]["class"] = "lab_scripts_gone:MotorPendulum"  # saved where a module of that name existed
    moved = tmp_path / "moved.npz"
    np.savez(moved, meta=np.array(json.dumps(meta)), **arrays)
    with pytest.raises(ValueError, match=r"moved\.npz: .*cannot import module 'lab_scripts_gone'.*plant_types="):
        load_trajectory(moved)
    assert type(load_trajectory(moved, plant_types=[user_rig.MotorPendulum])[1]) is user_rig.MotorPendulum
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        assert main(["animate", str(moved), "--out", str(tmp_path / "x.gif")]) == 2
    assert "lab_scripts_gone" in err.getvalue() and "--plant-type" in err.getvalue()
    with contextlib.redirect_stdout(io.StringIO()):
        assert (
            main(
                [
                    "animate",
                    str(moved),
                    "--out",
                    str(tmp_path / "x.gif"),
                    "--fps",
                    "2",
                    "--plant-type",
                    "user_rig:MotorPendulum",
                ]
            )
            == 0
        )
    with contextlib.redirect_stderr(err):
        assert main(["animate", str(moved), "--plant-type", "nope_module:Thing"]) == 2
    assert "--plant-type 'nope_module:Thing': cannot import module 'nope_module'" in err.getvalue()


def test_a_plant_with_neither_sketch_nor_angles_is_a_clear_error(motor_file, tmp_path):
    _, traj, _ = motor_file

    @plant_dataclass
    class Cart:
        m: float = 1.0
        state_dim = 2
        input_dim = 1

        def dynamics(self, x, u, disturbance=0.0):
            return jnp.stack([x[1], (u[0] + disturbance) / self.m])

    with pytest.raises(ValueError, match=r"plants\[0\]: Cart has no sketch\(x\) method and no angle_indices"):
        animate([traj], Cart(), ["cart"], tmp_path / "x.gif")


# ------------------------------------------------------------------ 6. the CLI names every file it wrote


def test_pendjax_tune_names_every_file_it_wrote(tmp_path, capsys, monkeypatch):
    from pendjax.storage import LOCK_NAME

    monkeypatch.syspath_prepend(str(TESTS))
    (tmp_path / "rig.toml").write_text(
        'plant = "user_rig:make_plant"\nfamily = "user_rig:make_family"\ninit = { kp = 1.0, kd = 0.05 }\n'
        "x0_low = [-0.3, -0.3]\nx0_high = [0.3, 0.3]\nhorizon = 0.05\nu_max = 0.4\nbatch = 2\ntest_batch = 2\n"
        "steps = 1\neval_every = 1\ncheckpoint_every = 1\n"
    )
    out = tmp_path / "run"
    assert main(["tune", "--config", str(tmp_path / "rig.toml"), "--out", str(out), "--no-progress"]) == 0
    line = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("wrote ")][-1]
    assert line.startswith(f"wrote {out}/")
    named = set(line.removeprefix(f"wrote {out}/").split(", "))
    on_disk = {p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file() and p.name != LOCK_NAME}
    assert named == on_disk and {"checkpoint.npz", "history.json", "summary.json"} <= named, (named, on_disk)
