"""Bad inputs to the tuning layer: configs (dicts and TOML files), problems, the loop's arguments and its run folder."""

from __future__ import annotations

import dataclasses
import functools

import jax.numpy as jnp
import numpy as np

from bad_input_helpers import a_file, plant, scratch
from pendjax.storage import RunFolderError
from pendjax.tune import (
    AntitheticSmoothing,
    CheckpointError,
    ConfigError,
    Objective,
    Problem,
    RobustAggregate,
    Schedule,
    TuneConfig,
    diagnose,
    load_config,
    perturb,
    search,
    tune,
    with_sharpness,
)
from pendjax.tune.families import as_family
from pendjax.validation import TrajectoryTooLarge
from probes import accepts, raises

V = ValueError
SMALL = dict(batch=4, test_batch=4, horizon=0.05, steps=2, eval_every=2, checkpoint_every=2)


def _gain_family(params):
    from pendjax import Clip
    from pendjax.controllers import StateFeedback

    return StateFeedback(K=params["K"][None, :], saturation=Clip(0.45))


@functools.cache
def problem():
    """A small problem from objects (a family that is a plain function): no synthesis to wait for."""
    from bad_input_helpers import ctrl

    return Problem(
        plant=plant(),
        family=_gain_family,
        initial_states=([0, -0.3, 0, 0], [0, 0.3, 0, 0]),
        start={"K": jnp.asarray(ctrl().K[0])},
        horizon=0.05,
        batch=4,
        test_batch=4,
    )


def cfg(**kw):
    return TuneConfig.from_dict(dict(SMALL, **kw))


def prob(**kw):
    return dataclasses.replace(problem(), **kw)


def toml(text):
    path = scratch() / "c.toml"
    path.write_text(text)
    return path


def binary_file():
    path = scratch() / "c.toml"
    path.write_bytes(b"\x89PNG\r\n\x1a\n\x00\xff")
    return path


def with_checkpoint(content=b"PK\x03\x04 not really"):
    folder = scratch()
    (folder / "checkpoint.npz").write_bytes(content)
    return folder


def _negative_masses(key, n):
    return plant().replace(m=-0.03 * jnp.ones(n))


PROBES = [
    # ---------------------------------------------------------------- configs
    raises("config/unknown-key", lambda: cfg(batchsize=3), ConfigError, r"unknown config key\(s\) \['batchsize'\]"),
    raises("config/steps-a-string", lambda: cfg(steps="many"), ConfigError, r"steps: expected int, got 'many'"),
    raises("config/steps-a-float", lambda: cfg(steps=2.5), ConfigError, r"steps: expected int, got 2\.5"),
    raises("config/steps-a-bool", lambda: cfg(steps=True), ConfigError, r"steps: expected int, got True"),
    raises("config/horizon-negative", lambda: cfg(horizon=-1.0), ConfigError, r"horizon: must be a positive number"),
    raises("config/dt-nan", lambda: cfg(dt=float("nan")), ConfigError, r"dt: must be a positive number, got nan"),
    raises("config/dt-above-horizon", lambda: cfg(dt=0.1), ConfigError, r"dt: must be smaller than the horizon"),
    raises("config/batch-zero", lambda: cfg(batch=0), ConfigError, r"batch: must be a positive integer, got 0"),
    raises("config/unknown-plant", lambda: cfg(plant="001"), ConfigError, r"plant: unknown plant '001'"),
    raises("config/unknown-family", lambda: cfg(family="pid"), ConfigError, r"family: unknown family 'pid'"),
    raises(
        "config/factory-module-missing",
        lambda: cfg(plant="nosuch.mod:make"),
        ConfigError,
        r"plant: cannot import 'nosuch\.mod'",
    ),
    raises(
        "config/factory-not-callable",
        lambda: cfg(plant="math:pi"),
        ConfigError,
        r"plant: 'math:pi' is not "
        r"callable",
    ),
    raises("config/x0-wrong-length", lambda: cfg(x0_low=[0, 0]), ConfigError, r"x0_low: needs 4 entries"),
    raises("config/x0-nan", lambda: cfg(x0_low=[0, float("nan"), 0, 0]), ConfigError, r"x0_low: must be finite"),
    raises(
        "config/x0-empty-box",
        lambda: cfg(x0_low=[0, 1, 0, 0], x0_high=[0, -1, 0, 0]),
        ConfigError,
        r"x0_low: empty initial-state distribution",
    ),
    raises("config/x0-strings", lambda: cfg(x0_low=["0", "0", "0", "0"]), ConfigError, r"x0_low: expected tuple"),
    raises(
        "config/spread-1",
        lambda: cfg(plant_spreads={"m": 1.0}),
        ConfigError,
        r"plant_spreads: spread of 'm' must be in \[0, 1\)",
    ),
    raises(
        "config/spread-unknown-field",
        lambda: cfg(plant_spreads={"mass": 0.1}),
        ConfigError,
        r"plant_spreads: plant 000 has no field 'mass'",
    ),
    raises(
        "config/objective-unknown-kind",
        lambda: cfg(objective={"kind": "h2"}),
        ConfigError,
        r"objective\.kind must be one of",
    ),
    raises("config/objective-unknown-key", lambda: cfg(objective={"weight": 1.0}), ConfigError, r"objective: "),
    raises(
        "config/cart-law-on-the-wheel",
        lambda: cfg(plant="004", family="smc"),
        ConfigError,
        r"family: 'smc' is a cart-pole law",
    ),
    raises(
        "config/init-unstable-pole",
        lambda: cfg(family="poles", init={"poles": [1.0, -1, -2, -3]}).problem(),
        ConfigError,
        r"init: poles: every pole must be stable",
    ),
    raises(
        "config/init-unknown-argument",
        lambda: cfg(family="lqr", init={"weights": [1.0]}).problem(),
        ConfigError,
        r"init: .*weights",
    ),
    raises(
        "config/not-a-table",
        lambda: TuneConfig.from_dict([("steps", 3)]),
        ConfigError,
        r"config must be a table of keys, got list",
    ),
    accepts(
        "config/numpy-numbers",
        lambda: cfg(steps=np.int64(3), lr=np.float32(0.1), horizon=np.float64(0.05)),
        lambda c: c.steps == 3 and isinstance(c.steps, int) and isinstance(c.lr, float),
    ),
    raises(
        "config/file-missing",
        lambda: load_config(scratch() / "missing.toml"),
        ConfigError,
        r"missing\.toml: no such config file",
    ),
    raises(
        "config/file-is-a-folder", lambda: load_config(scratch()), ConfigError, r"is a folder, not a TOML config file"
    ),
    raises("config/file-not-toml", lambda: load_config(toml("steps = = 3\n")), ConfigError, r"c\.toml: not valid TOML"),
    raises("config/file-binary", lambda: load_config(binary_file()), ConfigError, r"c\.toml: not valid TOML"),
    raises(
        "config/file-bad-value",
        lambda: load_config(toml("horizon = -2.0\n")),
        ConfigError,
        r"horizon: must be a positive number",
    ),
    # ---------------------------------------------------------------- problems
    raises(
        "problem/initial-states-a-number",
        lambda: prob(initial_states=5),
        V,
        r"initial_states must be a Box, a \(low, high\) pair or a function",
    ),
    raises(
        "problem/box-wrong-length",
        lambda: prob(initial_states=([0, 0], [0, 0])),
        V,
        r"initial_states: the box needs 4 bounds",
    ),
    raises(
        "problem/box-not-finite",
        lambda: prob(initial_states=([0, -np.inf, 0, 0], [0, 0, 0, 0])),
        V,
        r"Box: bounds must be finite",
    ),
    raises(
        "problem/sampler-wrong-shape",
        lambda: prob(initial_states=lambda key, n: jnp.zeros((n, 3))),
        V,
        r"initial_states: the sampler must return shape \(n, 4\)",
    ),
    raises("problem/dt-zero", lambda: prob(dt=0.0), V, r"dt must be a positive number of seconds"),
    raises("problem/horizon-string", lambda: prob(horizon="2 s"), V, r"horizon must be a positive number of seconds"),
    raises("problem/batch-zero", lambda: prob(batch=0), V, r"batch must be a positive integer, got 0"),
    raises("problem/seed-a-float", lambda: prob(seed=0.5), V, r"seed must be an integer, got 0\.5"),
    raises("problem/plants-a-list", lambda: prob(plants=[plant()]), V, r"plants must be relative spreads \(a dict\)"),
    raises(
        "problem/plant-spread-too-large",
        lambda: prob(plants={"m": 1.2}),
        V,
        r"plant spreads: the spread of 'm' must be a number in \[0, 1\)",
    ),
    raises(
        "problem/plant-sampler-draws-negative-masses",
        lambda: prob(plants=_negative_masses),
        V,
        r"plants: CartPole\.m must be finite and > 0 kg; member 0",
    ),
    raises(
        "problem/too-long-to-fit",
        lambda: prob(horizon=1e6, dt=1e-3, batch=128),
        TrajectoryTooLarge,
        r"Problem .* n_steps = 1000000000 .* records 128 rollouts",
    ),
    raises("problem/success-a-string", lambda: prob(success="upright"), V, r"success must be a criterion"),
    raises("problem/objective-a-number", lambda: prob(objective=3), V, r"objective must be an Objective"),
    raises(
        "problem/objective-weights-wrong-length",
        lambda: prob(objective=Objective(state_weights=(1.0, 2.0))),
        V,
        r"objective\.state_weights: need 4 weights",
    ),
    raises("problem/family-a-number", lambda: prob(family=3), V, r"family must be a controller family"),
    raises(
        "problem/start-without-floats",
        lambda: prob(start={"n": 3}),
        V,
        r"start: the parameters have no floating-point array to tune",
    ),
    # ---------------------------------------------------------------- the loop
    raises(
        "tune/steps-zero",
        lambda: tune(problem(), steps=0, progress=False),
        V,
        r"steps must be a positive integer, got 0",
    ),
    raises(
        "tune/eval-every-float",
        lambda: tune(problem(), steps=2, eval_every=1.5, progress=False),
        V,
        r"eval_every must be a positive integer",
    ),
    raises(
        "tune/optimizer-a-string",
        lambda: tune(problem(), "adam", steps=2, progress=False),
        V,
        r"optimizer must be an optax GradientTransformation, got str",
    ),
    raises(
        "tune/keep-unknown",
        lambda: tune(problem(), steps=2, keep="best-ever", progress=False),
        V,
        r"keep must be 'last' or 'best', got 'best-ever'",
    ),
    raises(
        "tune/callback-not-callable",
        lambda: tune(problem(), steps=2, callback="print", progress=False),
        V,
        r"callback must be a function of a StepInfo",
    ),
    raises(
        "tune/validation-batch-zero",
        lambda: tune(problem(), steps=2, validation_batch=0, progress=False),
        V,
        r"validation_batch must be a positive integer, got 0",
    ),
    raises(
        "tune/schedule-a-dict",
        lambda: tune(problem(), steps=2, schedule={"horizon": 1.0}, progress=False),
        V,
        r"schedule must be a pendjax\.tune\.Schedule",
    ),
    raises(
        "tune/gradient-a-string",
        lambda: tune(problem(), steps=2, gradient="analytic", progress=False),
        V,
        r"gradient must be an estimator",
    ),
    raises(
        "tune/problem-a-dict",
        lambda: tune(SMALL, progress=False),
        V,
        r"problem must be a pendjax\.tune\.Problem or TuneConfig, got dict",
    ),
    raises(
        "tune/resume-a-string",
        lambda: tune(problem(), steps=2, resume="yes", out=scratch(), progress=False),
        V,
        r"resume must be True or False",
    ),
    raises(
        "tune/resume-without-out",
        lambda: tune(problem(), steps=2, resume=True, progress=False),
        CheckpointError,
        r"resume needs the run folder \(out\)",
    ),
    raises(
        "tune/out-is-a-file",
        lambda: tune(problem(), steps=2, out=a_file(), progress=False),
        RunFolderError,
        r"out: .*a_file is a file, not a folder",
    ),
    raises(
        "tune/out-under-a-file",
        lambda: tune(problem(), steps=2, out=a_file() / "run", progress=False),
        RunFolderError,
        r"out: cannot create .*a_file/run: a part of its path is a file",
    ),
    raises(
        "tune/out-a-number",
        lambda: tune(problem(), steps=2, out=3, progress=False),
        RunFolderError,
        r"out must be a folder path, got int 3",
    ),
    raises(
        "tune/resume-an-empty-folder",
        lambda: tune(problem(), steps=2, out=scratch(), resume=True, progress=False),
        CheckpointError,
        r"checkpoint\.npz: no checkpoint to resume from",
    ),
    raises(
        "tune/existing-checkpoint-is-never-overwritten",
        lambda: tune(problem(), steps=2, out=with_checkpoint(), progress=False),
        CheckpointError,
        r"checkpoint\.npz exists: pass resume=True",
    ),
    raises(
        "tune/resume-a-corrupt-checkpoint",
        lambda: tune(problem(), steps=2, out=with_checkpoint(), resume=True, progress=False),
        CheckpointError,
        r"checkpoint\.npz: corrupt checkpoint .* left untouched",
    ),
    raises(
        "schedule/not-from-step-0",
        lambda: Schedule(horizon=((5, 1.0),)),
        V,
        r"Schedule\.horizon: stages must start at step 0",
    ),
    raises(
        "schedule/negative-sharpness",
        lambda: Schedule(sharpness=((0, -1.0),)),
        V,
        r"Schedule\.sharpness: values must be positive",
    ),
    raises(
        "with-sharpness/family-without-one",
        lambda: with_sharpness(as_family(lambda p: None), 10.0),
        V,
        r"FunctionFamily has no sharpness to schedule",
    ),
    raises(
        "estimator/robust-fraction-a-string",
        lambda: RobustAggregate(fraction="0.1"),
        V,
        r"RobustAggregate\.fraction must be a number in \[0, 0\.5\), got '0\.1'",
    ),
    raises(
        "estimator/robust-fraction-half",
        lambda: RobustAggregate(fraction=0.5),
        V,
        r"RobustAggregate\.fraction must be (a number )?in \[0, 0\.5\)",
    ),
    raises(
        "estimator/robust-unknown-method",
        lambda: RobustAggregate(method="mean"),
        V,
        r"RobustAggregate\.method must be 'trimmed', 'median' or 'clip'",
    ),
    raises(
        "estimator/antithetic-sigma-a-string",
        lambda: AntitheticSmoothing(sigma="small"),
        V,
        r"AntitheticSmoothing\.sigma must be a number > 0, got 'small'",
    ),
    raises(
        "estimator/antithetic-no-directions",
        lambda: AntitheticSmoothing(directions=0),
        V,
        r"AntitheticSmoothing(\.directions must be an integer >= 1| needs sigma > 0 and directions >= 1), got",
    ),
    raises("search/perturb-n-zero", lambda: perturb(problem().start, 0), V, r"n must be a positive integer, got 0"),
    raises(
        "search/perturb-scale-negative",
        lambda: perturb(problem().start, 3, scale=-0.5),
        V,
        r"scale must be a finite number >= 0",
    ),
    raises(
        "search/perturb-scale-dict-bad",
        lambda: perturb(problem().start, 3, scale={"K": "big"}),
        V,
        r"scale: every value must be a finite number >= 0, got \{'K': 'big'\}",
    ),
    raises(
        "search/problem-a-config",
        lambda: search(cfg(), perturb(problem().start, 2)),
        V,
        r"problem must be a pendjax\.tune\.Problem, got TuneConfig",
    ),
    raises(
        "search/candidates-without-floats",
        lambda: search(problem(), {"n": np.arange(3)}),
        V,
        r"candidates: no floating-point arrays",
    ),
    raises(
        "search/candidates-of-different-counts",
        lambda: search(problem(), {"a": jnp.zeros((3, 4)), "b": jnp.zeros((2, 4))}),
        V,
        r"candidates: every floating-point array needs the same leading \(candidate\) axis",
    ),
    raises(
        "search/n-states-zero",
        lambda: search(problem(), perturb(problem().start, 2), n_states=0),
        V,
        r"n_states must be a positive integer, got 0",
    ),
    raises(
        "search/chunk-a-float",
        lambda: search(problem(), perturb(problem().start, 2), chunk=2.5),
        V,
        r"chunk must be a positive integer",
    ),
    raises("diagnose/one-draw", lambda: diagnose(problem(), draws=1), V, r"draws must be an integer >= 2"),
    raises("diagnose/problem-a-config", lambda: diagnose(cfg()), V, r"problem must be a pendjax\.tune\.Problem"),
    raises("objective/unknown-kind", lambda: Objective(kind="h2"), V, r"objective\.kind must be one of"),
    raises("objective/unknown-aggregate", lambda: Objective(aggregate="median"), V, r"aggregate must be one of"),
]
