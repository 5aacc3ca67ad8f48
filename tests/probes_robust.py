"""Bad inputs to the robustness layer (Monte Carlo, basins, margins, sampling sweeps) and its success criterion."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from bad_input_helpers import ctrl, plant, x0
from pendjax import metrics, robust
from pendjax.controllers import presets
from pendjax.plants import reaction_wheel_004
from probes import raises

V = ValueError
# Short rollouts: every probe below is refused before the first one, except the one accepted Monte Carlo.
KW = dict(duration=0.01, dt=1e-3)


def mc(**kw):
    args = dict(spreads={"m": 0.3}, n=8, **KW)
    args.update(kw)
    return robust.monte_carlo(args.pop("plant", plant()), args.pop("controller", ctrl()), args.pop("x0", x0()), **args)


def ev(**kw):
    args = dict(x0=jnp.zeros((4, 4)), x0_axis=0, **KW)
    args.update(kw)
    return robust.evaluate_batch(plant(), ctrl(), args.pop("x0"), **args)


def basin(**kw):
    return robust.basin(plant(), ctrl(), **{"resolution": 4, **KW, **kw})


def margin(**kw):
    return robust.disturbance_margin(plant(), ctrl(), kw.pop("x0", plant().upright()), **{"high": 1.0, **KW, **kw})


PROBES = [
    # ---------------------------------------------------------------- Monte Carlo
    raises(
        "montecarlo/relative-spread-1.5-draws-negative-masses",
        lambda: mc(spreads={"m": 1.5}, n=100),
        V,
        r"spreads=\{'m': 1\.5\} with distribution='uniform' draws plants outside the model's range: CartPole\.m "
        r"must be finite and > 0 kg, but \d+ of 100 draws are not .* use a spread below 1",
    ),
    raises(
        "montecarlo/normal-draws-are-unbounded",
        lambda: mc(spreads={"m": 0.5}, n=400, distribution="normal"),
        V,
        r"distribution='normal' draws plants outside the model's range: CartPole\.m .* normal draws are "
        r"unbounded",
    ),
    raises(
        "montecarlo/absolute-spread-crosses-zero",
        lambda: mc(spreads={"l": 1.0}, relative=False, n=50),
        V,
        r"CartPole\.l must be finite and > 0 m, but \d+ of 50 draws are not",
    ),
    raises("montecarlo/n-zero", lambda: mc(n=0), V, r"n must be a positive integer, got 0"),
    raises("montecarlo/n-float", lambda: mc(n=10.5), V, r"n must be a positive integer, got float 10\.5"),
    raises("montecarlo/n-negative", lambda: mc(n=-3), V, r"n must be a positive integer, got -3"),
    raises("montecarlo/spreads-empty", lambda: mc(spreads={}), V, r"spreads.*at least one"),
    raises("montecarlo/spreads-a-list", lambda: mc(spreads=["m", 0.3]), V, r"spreads must be a dict of plant field"),
    raises("montecarlo/unknown-field", lambda: mc(spreads={"mass": 0.1}), V, r"spreads: CartPole has no field 'mass'"),
    raises(
        "montecarlo/negative-spread",
        lambda: mc(spreads={"m": -0.1}),
        V,
        r"spreads\['m'\] must be a finite number >= 0, got -0\.1",
    ),
    raises(
        "montecarlo/string-spread",
        lambda: mc(spreads={"m": "0.1"}),
        V,
        r"spreads\['m'\] must be a finite number >= 0, got '0\.1'",
    ),
    raises("montecarlo/nan-spread", lambda: mc(spreads={"m": float("nan")}), V, r"spreads\['m'\] must be a finite"),
    raises(
        "montecarlo/static-field",
        lambda: robust.monte_carlo(
            reaction_wheel_004(),
            presets.up_controller_004(),
            jnp.zeros(4),
            spreads={"coulomb_sharpness": 0.1},
            n=4,
            **KW,
        ),
        V,
        r"spreads: ReactionWheel\.coulomb_sharpness is not a numeric parameter to vary",
    ),
    raises(
        "montecarlo/unknown-distribution",
        lambda: mc(distribution="gaussian"),
        V,
        r"distribution must be 'uniform', 'normal' or 'grid', got 'gaussian'",
    ),
    raises("montecarlo/key-an-int", lambda: mc(key=3), V, r"key must be a JAX random key .* got int 3"),
    raises("montecarlo/worst-k-negative", lambda: mc(worst_k=-1), V, r"worst_k must be a non-negative integer"),
    raises("montecarlo/relative-a-string", lambda: mc(relative="yes"), V, r"relative must be True or False"),
    raises("montecarlo/x0-wrong-shape", lambda: mc(x0=jnp.zeros(3)), V, r"x0 must have shape \(4,\)"),
    raises("montecarlo/chunk-size-zero", lambda: mc(chunk_size=0), V, r"chunk_size must be a positive integer, got 0"),
    # numpy scalars pass the checks of spreads, n and worst_k: the call gets as far as the rollouts' own boundary
    # (a wrong x0 stops it there, before anything compiles; tests/test_robust.py runs the whole thing).
    raises(
        "montecarlo/numpy-spread-and-n-are-accepted",
        lambda: mc(spreads={"m": np.float32(0.2)}, n=np.int64(4), worst_k=np.int32(2), x0=jnp.zeros(3)),
        V,
        r"^x0 must have shape \(4,\)",
    ),
    # ---------------------------------------------------------------- chunked evaluation
    raises("evaluate/chunk-size-zero", lambda: ev(chunk_size=0), V, r"chunk_size must be a positive integer, got 0"),
    raises("evaluate/chunk-size-float", lambda: ev(chunk_size=2.5), V, r"chunk_size must be a positive integer"),
    raises("evaluate/record-every-zero", lambda: ev(record_every=0), V, r"record_every must be a positive integer"),
    raises(
        "evaluate/duration-negative",
        lambda: ev(duration=-1.0),
        V,
        r"duration must be a positive number of "
        r"seconds",
    ),
    raises("evaluate/dt-string", lambda: ev(dt="1ms"), V, r"dt must be a positive number of seconds, got '1ms'"),
    raises(
        "evaluate/axis-1",
        lambda: ev(x0=jnp.zeros((4, 4)), x0_axis=1),
        V,
        r"x0_axis must be (one of \[0, None\]|None or 0), got 1",
    ),
    raises("evaluate/no-batched-axis", lambda: ev(x0=x0(), x0_axis=None), V, r"at least one of plant"),
    raises(
        "evaluate/nan-state-in-the-last-chunk",
        lambda: ev(x0=jnp.zeros((10, 4)).at[9, 1].set(jnp.nan), chunk_size=2),
        V,
        r"x0 must be finite: member 9 of the batch",
    ),
    raises(
        "evaluate/bad-plant-member-in-the-last-chunk",
        lambda: robust.evaluate_batch(
            plant().replace(m=jnp.full(10, 0.03).at[9].set(-1.0)), ctrl(), x0(), plant_axis=0, chunk_size=2, **KW
        ),
        V,
        r"plant: CartPole\.m must be finite and > 0 kg; member 9",
    ),
    raises("evaluate/success-not-callable", lambda: ev(success="upright"), V, r"success must be a criterion"),
    raises("evaluate/dtype-integer", lambda: ev(dtype=jnp.int32), V, r"dtype must be a floating dtype"),
    raises("evaluate/disturbance-a-number", lambda: ev(disturbance=1.0), V, r"disturbance must be a signal"),
    raises(
        "evaluate/angle-tolerance-negative",
        lambda: ev(angle_tol=-0.1),
        V,
        r"Upright\.angle_tol must be a positive number",
    ),
    # ---------------------------------------------------------------- basins
    raises("basin/resolution-zero", lambda: basin(resolution=0), V, r"resolution must be a positive integer, got 0"),
    raises("basin/resolution-one", lambda: basin(resolution=1), V, r"resolution must be at least 2 points per axis"),
    raises("basin/resolution-float", lambda: basin(resolution=8.5), V, r"resolution must be a positive integer"),
    raises(
        "basin/resolution-triple",
        lambda: basin(resolution=(4, 4, 4)),
        V,
        r"resolution must be an integer >= 2 or a pair \(n_theta, n_theta_dot\)",
    ),
    raises(
        "basin/range-reversed", lambda: basin(theta_range=(0.6, -0.6)), V, r"theta_range must be finite with low < high"
    ),
    raises(
        "basin/range-nan",
        lambda: basin(theta_dot_range=(float("nan"), 1.0)),
        V,
        r"theta_dot_range must be finite with low < high",
    ),
    raises("basin/range-a-number", lambda: basin(theta_range=0.6), V, r"theta_range must be a pair \(low, high\)"),
    raises("basin/axes-equal", lambda: basin(axes=(1, 1)), V, r"axes must be two different state indices in \[0, 4\)"),
    raises("basin/axes-out-of-range", lambda: basin(axes=(1, 9)), V, r"axes must be two different state indices"),
    raises("basin/axes-strings", lambda: basin(axes=("theta", "theta_dot")), V, r"axes must be two state indices"),
    raises(
        "basin/base-state-wrong-shape", lambda: basin(base_state=[0.0, 0.0]), V, r"base_state must be 4 finite numbers"
    ),
    raises(
        "basin/base-state-nan",
        lambda: basin(base_state=[float("nan"), 0, 0, 0]),
        V,
        r"base_state must be 4 finite numbers",
    ),
    # ---------------------------------------------------------------- margins and sweeps
    raises(
        "margin/unknown-kind", lambda: margin(kind="kick"), V, r"kind must be one of \['impulse', 'pulse', 'step'\]"
    ),
    raises("margin/high-negative", lambda: margin(high=-1.0), V, r"high must be (a positive number|> 0).*-1\.0"),
    raises("margin/high-string", lambda: margin(high="2"), V, r"high must be a positive number, got '2'"),
    raises("margin/iterations-float", lambda: margin(iterations=2.5), V, r"iterations must be a non-negative integer"),
    raises("margin/scan-zero", lambda: margin(scan=0), V, r"scan must be a positive integer, got 0"),
    raises("margin/width-zero", lambda: margin(width=0.0), V, r"width must be a positive number of seconds"),
    raises("margin/start-negative", lambda: margin(start=-0.5), V, r"start must be a non-negative number of seconds"),
    raises("margin/x0-wrong-shape", lambda: margin(x0=jnp.zeros(3)), V, r"x0 must have shape \(4,\) for CartPole"),
    raises(
        "margin/x0-batch-without-axis",
        lambda: margin(x0=jnp.zeros((2, 4))),
        V,
        r"x0 must have shape \(4,\) for CartPole.*got shape \(2, 4\)",
    ),
    raises("margin/controller-axis-1", lambda: margin(controller_axis=1), V, r"controller_axis must be None or 0"),
    raises(
        "margin/mismatched-batches",
        lambda: robust.disturbance_margin(
            plant(),
            jax.tree.map(lambda a: jnp.stack([a] * 2), ctrl()),
            jnp.zeros((3, 4)),
            controller_axis=0,
            x0_axis=0,
            high=1.0,
            **KW,
        ),
        V,
        r"the batched arguments must share one batch size, got 2 \(controller\.K\), 3 \(x0\)",
    ),
    raises(
        "initial-margin/zero-direction",
        lambda: robust.initial_margin(plant(), ctrl(), direction=[0, 0, 0, 0], **KW),
        V,
        r"direction must be 4 finite numbers, not all zero",
    ),
    raises(
        "initial-margin/direction-wrong-shape",
        lambda: robust.initial_margin(plant(), ctrl(), direction=[1, 0], **KW),
        V,
        r"direction must be 4 finite numbers",
    ),
    raises(
        "initial-margin/high-zero",
        lambda: robust.initial_margin(plant(), ctrl(), high=0.0, **KW),
        V,
        r"high must be (a positive number|> 0).*0\.0",
    ),
    raises(
        "sampling/no-periods",
        lambda: robust.sampling_sweep(plant(), lambda T0: ctrl(), [], x0(), **KW),
        V,
        r"periods must name at least one sampling period",
    ),
    raises(
        "sampling/negative-period",
        lambda: robust.sampling_sweep(plant(), lambda T0: ctrl(), [0.01, -0.01], x0(), **KW),
        V,
        r"periods must be a positive number of seconds, got -0\.01",
    ),
    raises(
        "sampling/periods-a-number",
        lambda: robust.sampling_sweep(plant(), lambda T0: ctrl(), 0.01, x0(), **KW),
        V,
        r"periods must be a sequence of sampling periods",
    ),
    raises(
        "sampling/controller-maker-not-callable",
        lambda: robust.sampling_sweep(plant(), ctrl(), [0.01], x0(), **KW),
        V,
        r"make_controller must be a function T0 -> controller",
    ),
    # ---------------------------------------------------------------- the success criterion
    raises(
        "upright/negative-tolerance",
        lambda: metrics.Upright(angle_tol=-1.0),
        V,
        r"Upright\.angle_tol must be a positive number, got -1\.0",
    ),
    raises(
        "upright/window-nan", lambda: metrics.Upright(window=float("nan")), V, r"Upright\.window must be a positive"
    ),
    raises(
        "upright/position-limit-zero",
        lambda: metrics.Upright(position_limit=0.0),
        V,
        r"Upright\.position_limit must be a positive number or None",
    ),
    raises(
        "upright/mismatched-indices",
        lambda: metrics.Upright(angles=(1,), rates=(2, 3)).indices(plant()),
        V,
        r"Upright: angles \(1,\) and rates \(2, 3\) must be as many",
    ),
]
