import json
import os
import signal
import subprocess
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import pendjax as pj
from pendjax.tune import DEFAULT_TUNE, CheckpointError, ConfigError, TuneConfig, aggregate, tune

SMALL = dict(batch=8, test_batch=16, horizon=0.3, steps=12, eval_every=6, checkpoint_every=4)


def test_tuning_loss_gradient_matches_central_differences():
    for family, init in (("lqr", {}), ("poles", {"poles": [-3.0, -4.0, -5.0, -6.0]})):
        cfg = TuneConfig.from_dict(dict(family=family, init=init, horizon=0.5))
        problem = cfg.problem()
        params = problem.start
        x0 = problem.sample_x0(jax.random.PRNGKey(0), 8)
        loss = jax.jit(problem.loss)
        grads = jax.jit(jax.grad(problem.loss))(params, x0)  # one program, as a tuning step computes it
        for name, value in params.items():
            for i in range(value.shape[0]):
                h = 1e-6
                e = jnp.zeros_like(value).at[i].set(h)
                fd = (loss({**params, name: value + e}, x0) - loss({**params, name: value - e}, x0)) / (2 * h)
                assert float(grads[name][i]) == pytest.approx(float(fd), rel=1e-5, abs=1e-10), (family, name, i)


def test_aggregations():
    c = jnp.arange(10.0)
    assert float(aggregate(c, "mean")) == 4.5
    assert float(aggregate(c, "cvar", alpha=0.8)) == pytest.approx(8.5)  # the worst 2
    assert float(c.max()) - 0.5 < float(aggregate(c, "softmax", temperature=0.01)) <= float(c.max())


# 000 pole tuning from the document's failing poles at -1 to success on every held-out state:
# the README's tuning example, run and checked by tests/test_readme.py.


def test_000_lqr_tuning_beats_the_documents_best_poles(tmp_path):
    cfg = TuneConfig.from_dict(dict(DEFAULT_TUNE, batch=64, test_batch=128, steps=100, eval_every=50))
    result = tune(cfg, progress=False)
    from pendjax.tune.report import write_report

    report = write_report(result, tmp_path)
    c = report["comparison"]
    tuned, doc = c["tuned"]["metrics"], c["document poles at -10"]["metrics"]
    assert tuned["objective_hard"] < doc["objective_hard"]
    assert tuned["success_rate"] >= doc["success_rate"]
    assert "tuned beats document poles at -10" in report["text"]
    for name in ("summary.json", "table.md", "loss.png", "trajectories.png", "history.json"):
        assert (tmp_path / name).stat().st_size > 100


class _SometimesNaN:
    """A user's initial-state sampler that returns NaN states for some keys (a broken data source)."""

    def __init__(self, box, p):
        self.box, self.p = box, p

    def __call__(self, key, n):
        x = self.box(key, n)
        return jnp.where(jax.random.uniform(jax.random.fold_in(key, 99)) < self.p, jnp.nan, x)


def test_non_finite_steps_are_rejected_and_counted_whatever_the_cause():
    """A sampler that poisons some batches: exactly those steps are rejected, the parameters stay where
    they were (seen by the callback), and later steps go on from the last good parameters."""
    import dataclasses

    problem = TuneConfig.from_dict(SMALL).problem()
    problem = dataclasses.replace(problem, initial_states=_SometimesNaN(problem.initial_states, 0.3))
    poisoned = {s + 1 for s in range(SMALL["steps"]) if not np.all(np.isfinite(np.asarray(problem.train_batch(s)[0])))}
    assert 1 <= len(poisoned) < SMALL["steps"]
    seen = []
    # keep="last" and no step control: nothing is validated (the poisoned sampler would poison that draw too,
    # and a broken validation draw is an error before the first step) and no other rule rejects steps.
    result = tune(
        problem,
        steps=SMALL["steps"],
        eval_every=6,
        progress=False,
        keep="last",
        step_control=None,
        callback=lambda info: seen.append((info.step, info.accepted, jax.tree.map(np.asarray, info.params))),
    )
    assert result.n_rejected == len(poisoned)
    assert {h["step"] for h in result.history if not h["accepted"]} == poisoned
    assert all(h["loss"] is None for h in result.history if not h["accepted"])
    for (_, accepted, params), (_, _, before) in zip(seen[1:], seen[:-1]):
        if not accepted:
            for k in params:
                np.testing.assert_array_equal(params[k], before[k])
    assert all(np.all(np.isfinite(np.asarray(v))) for v in result.params.values())


def test_checkpoint_resume_equals_an_uninterrupted_run(tmp_path):
    cfg = TuneConfig.from_dict(SMALL)
    full = tune(cfg, out=tmp_path / "full", progress=False)
    part = tmp_path / "part"
    # Interrupted by the callback after step 5 (it checkpoints before stopping).
    tune(cfg, out=part, progress=False, callback=lambda info: info.step >= 5)
    resumed = tune(cfg, out=part, resume=True, progress=False)
    for k in full.params:
        np.testing.assert_array_equal(np.asarray(resumed.params[k]), np.asarray(full.params[k]))
    assert [h["step"] for h in resumed.history] == list(range(1, cfg.steps + 1))


def test_sigkill_mid_run_then_resume_gives_the_same_final_parameters(tmp_path):
    env = dict(os.environ, JAX_PLATFORMS="cpu", PENDJAX_HOST_DEVICES="1")
    settings = dict(SMALL, steps=40, checkpoint_every=2)
    sets = [f"--set={k}={json.dumps(v)}" for k, v in settings.items()]
    base = [sys.executable, "-m", "pendjax.cli", "tune", "--no-progress", *sets]
    full, killed = tmp_path / "full", tmp_path / "killed"
    # The uninterrupted reference is the same command in a process of its own, beside the one to be killed: the
    # pytest worker's state (its device count, what earlier tests switched) is not the CLI's, so an in-process
    # reference could differ in the last bits for reasons that have nothing to do with resuming.
    reference = subprocess.Popen(
        [*base, "--out", str(full)], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
    )

    def step_of(ckpt):
        return json.loads(bytes(np.load(ckpt)["meta"]).decode())["step"] if ckpt.exists() else 0

    # The run to be killed starts once the reference has taken a step, and the resumed run once the reference
    # has finished: both then load the reference's compiled programs from the session's compilation cache
    # (conftest.py) instead of compiling them again (the same executables, so the same arithmetic).
    deadline = time.time() + 300
    while time.time() < deadline and reference.poll() is None and step_of(full / "checkpoint.npz") < 2:
        time.sleep(0.05)
    proc = subprocess.Popen(
        [*base, "--out", str(killed)], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    ckpt = killed / "checkpoint.npz"
    deadline = time.time() + 120
    while time.time() < deadline:
        if ckpt.exists():
            meta = json.loads(bytes(np.load(ckpt)["meta"]).decode())
            if 4 <= meta["step"] < 40:
                break
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    step_at_kill = json.loads(bytes(np.load(ckpt)["meta"]).decode())["step"]
    assert step_at_kill < 40, "the run finished before it could be killed"
    assert reference.wait(timeout=600) == 0, reference.stderr.read()
    reference.stderr.close()
    subprocess.run(
        [sys.executable, "-m", "pendjax.cli", "tune", "--no-progress", "--resume", str(killed)],
        check=True,
        env=env,
        capture_output=True,
    )
    a, b = np.load(full / "checkpoint.npz"), np.load(ckpt)
    assert json.loads(bytes(a["meta"]).decode())["step"] == 40
    for key in a.files:
        if key != "meta":
            np.testing.assert_array_equal(a[key], b[key])


def test_a_second_run_into_a_live_folder_is_refused_and_nothing_is_lost(tmp_path):
    """Two `pendjax tune` runs into one --out: the second is refused while the first holds the folder (naming
    its pid), the first finishes with its results intact, and a run started after it is refused too (its
    checkpoint is never overwritten)."""
    import contextlib
    import io

    from pendjax.cli import main

    env = dict(os.environ, JAX_PLATFORMS="cpu", PENDJAX_HOST_DEVICES="1")
    settings = dict(batch=4, test_batch=4, horizon=0.05, steps=2, eval_every=2, checkpoint_every=2)
    argv = [
        "tune",
        "--no-progress",
        *[f"--set={k}={json.dumps(v)}" for k, v in settings.items()],
        "--out",
        str(tmp_path / "run"),
    ]
    first = subprocess.Popen(
        [sys.executable, "-m", "pendjax.cli", *argv],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    lock = tmp_path / "run" / ".pendjax-run.lock"
    deadline = time.time() + 120
    while time.time() < deadline and first.poll() is None:
        if lock.exists() and f'"pid": {first.pid}' in lock.read_text():
            break
        time.sleep(0.02)
    assert first.poll() is None, first.stderr.read()

    def second():
        err = io.StringIO()
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
            return main(argv), err.getvalue()

    code, err = second()
    assert code == 2 and f"is in use by another run (pid {first.pid}" in err, err
    assert first.wait(timeout=600) == 0, first.stderr.read()
    first.stderr.close()
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["config"]["steps"] == 2
    assert json.loads(bytes(np.load(tmp_path / "run" / "checkpoint.npz")["meta"]).decode())["step"] == 2
    assert not lock.exists()
    before = (tmp_path / "run" / "checkpoint.npz").read_bytes()
    code, err = second()
    assert code == 2 and "exists: pass resume=True" in err, err
    assert (tmp_path / "run" / "checkpoint.npz").read_bytes() == before


def test_existing_corrupt_or_mismatched_checkpoints_are_clear_errors(tmp_path):
    cfg = TuneConfig.from_dict(dict(SMALL, steps=4))
    tune(cfg, out=tmp_path, progress=False)
    with pytest.raises(CheckpointError, match="exists: pass resume=True"):
        tune(cfg, out=tmp_path, progress=False)
    other = TuneConfig.from_dict(dict(SMALL, steps=4, lr=0.01))
    with pytest.raises(CheckpointError, match=r"different configuration \(differs in \['lr'\]\)"):
        tune(other, out=tmp_path, resume=True, progress=False)
    ckpt = tmp_path / "checkpoint.npz"
    before = ckpt.read_bytes()
    ckpt.write_bytes(before[: len(before) // 2])
    with pytest.raises(CheckpointError, match="corrupt checkpoint"):
        tune(cfg, out=tmp_path, resume=True, progress=False)
    assert len(ckpt.read_bytes()) == len(before) // 2  # left untouched


@pytest.mark.parametrize(
    "raw, key",
    [
        ({"plant": "001"}, "plant"),
        ({"horizon": -1.0}, "horizon"),
        ({"family": "pid"}, "family"),
        ({"x0_low": [0, 1, 0, 0], "x0_high": [0, -1, 0, 0]}, "x0_low"),
        ({"batch": 0}, "batch"),
        ({"steps": "many"}, "steps"),
        ({"lr": "fast"}, "lr"),
        ({"batchsize": 3}, "batchsize"),
        ({"objective": {"kind": "h2"}}, "objective.kind"),
        ({"x0_low": [0, 0]}, "x0_low"),
    ],
)
def test_bad_configs_are_rejected_naming_the_key(raw, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        TuneConfig.from_dict(raw)


def test_bad_init_is_a_config_error():
    with pytest.raises(ConfigError, match="init"):
        TuneConfig.from_dict({"family": "poles", "init": {"poles": [1.0, -1.0, -2.0, -3.0]}}).problem()
    with pytest.raises(ConfigError, match="init"):
        TuneConfig.from_dict({"family": "lqr", "init": {"weights": [1.0]}}).problem()


def test_cli_rejects_a_bad_toml_config(tmp_path, capsys):
    from pendjax.cli import main

    (tmp_path / "bad.toml").write_text('plant = "000"\nhorizon = -2.0\n')
    assert main(["tune", "--config", str(tmp_path / "bad.toml"), "--out", str(tmp_path / "o")]) == 2
    assert "horizon" in capsys.readouterr().err


# The 002 SMC and 003 energy tunings are checked, held out under hard switching, by the
# doc_002 and doc_003 studies' quick runs (tests/test_studies.py).


def test_004_pole_family_with_a_complex_pair_reproduces_the_placed_gain():
    from pendjax.design import place

    cfg = TuneConfig.from_dict(
        dict(
            plant="004",
            family="poles",
            u_max=50.0,
            x0_low=[-0.3, 0, 0, 0],
            x0_high=[0.3, 0, 0, 0],
            init={"poles": [-3.9, -0.05], "pairs": [[-3.9, 8.65]]},
        )
    )
    problem = cfg.problem()
    fam = problem.family
    assert (fam.n_real, fam.n_pairs) == (2, 1)
    assert problem.success.indices(problem.plant) == ((0,), (2,))  # θ_p of the wheel pendulum, from the plant
    A, B = pj.linearize(problem.plant)
    K = place(A, B, np.array([-3.9, -0.05, -3.9 + 8.65j, -3.9 - 8.65j]))
    np.testing.assert_allclose(np.asarray(fam.gain(fam.init(**cfg.init))), np.asarray(K), rtol=1e-9)


@pytest.mark.parametrize(
    "raw, match",
    [
        (dict(plant="004", family="smc"), "cart-pole law"),
        (dict(plant="004", family="poles", init={"poles": [-1.0, -2.0, -3.0]}), "expected 4 real poles"),
        (dict(plant="000", family="poles", init={"poles": [-1.0, -2.0, -3.0, 0.5]}), "stable"),
    ],
)
def test_bad_pole_and_plant_configs_are_named(raw, match):
    with pytest.raises(ConfigError, match=match):
        TuneConfig.from_dict(raw).problem()


def test_robust_tuning_beats_nominal_tuning_on_held_out_perturbed_plants():
    """Tuned over plants with m and l off by up to ±40 % (CVaR₀.₈), against the same tuning on the
    nominal plant only, both judged on held-out perturbed plants and initial states."""
    from pendjax.tune import evaluate

    spreads = {"m": 0.4, "l": 0.4}
    base = dict(
        DEFAULT_TUNE, batch=32, test_batch=128, steps=50, eval_every=50, x0_low=[0, -0.6, 0, 0], x0_high=[0, 0.6, 0, 0]
    )
    nominal = tune(TuneConfig.from_dict(base), progress=False)
    robust = tune(
        TuneConfig.from_dict(dict(base, plant_spreads=spreads, objective={"aggregate": "cvar", "alpha": 0.8})),
        progress=False,
    )
    problem = TuneConfig.from_dict(dict(base, plant_spreads=spreads, test_seed=7)).problem()
    x, plants = problem.test_set()
    fam = problem.family
    m = {
        name: evaluate(problem, fam.build(r.params, False), fam.build(r.params, True), x, plants)
        for name, r in (("nominal", nominal), ("robust", robust))
    }
    assert m["robust"]["success_rate"] >= m["nominal"]["success_rate"]
    assert m["robust"]["cvar90_hard"] < m["nominal"]["cvar90_hard"]


def test_plant_spreads_are_checked():
    with pytest.raises(ConfigError, match="plant_spreads"):
        TuneConfig.from_dict({"plant_spreads": {"mass": 0.1}})
    with pytest.raises(ConfigError, match="plant_spreads"):
        TuneConfig.from_dict({"plant_spreads": {"m": 1.5}})
