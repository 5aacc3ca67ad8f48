"""Swing-up and catch, tuned: the 000 rod the document could not catch, the 003 rig and the 004 wheel.

000 (|F| ≤ 0.45 N, 10 s, the cart within ±1 m): the document's hybrid
(bang-bang outside ±30°, poles at -10 inside) against the hybrid family of
:class:`~pendjax.tune.SwingUpFamily` (energy pumping with cart centring,
coasting above an energy, capture angle, the stabiliser's four poles; every
one tuned). Held out, under the hard limit at 1 ms: starts near hanging
(θ = π ± 0.1 rad, θ̇ ± 0.3 rad/s), at 90° and at 150° (± 0.1 rad), and
10 ms pushes of ±2 N from upright. Then:

1. the gradient's health at the start (:func:`~pendjax.tune.diagnose`);
2. the methods on one rollout budget, from the same start on the nominal
   plant: plain gradient, with a sharpness homotopy, with a horizon
   curriculum, with robust aggregation (per-trajectory gradients clipped),
   zeroth order (antithetic smoothing on the hard loop) and a global
   search over a population of designs;
3. the tuned design (zeroth order from the start), and a robust one
   (search over designs then zeroth-order refinement, both on plants with
   rod mass and length off by up to ±20 %), judged on held-out nominal and
   perturbed plants.

Training rollouts use dt = 2 ms; every reported number is the hard loop at
dt = 1 ms. The objective of all of them: time outside a 5° cone around
upright plus 10 ∫ relu(|x| - 0.8 m)² dt (smooth: a sigmoid of the cone's
margin).

003 (the lab rig, |u| ≤ 1; its rail length is not given, so no cart limit,
the excursion reported) and 004 (|u| ≤ 50; the wheel may keep turning):
the document's supervisor and swing-up against the same families tuned
(zeroth order), from near hanging.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from pendjax.metrics import Upright
    from pendjax.tune import Problem

CONE_DEG = 5.0
X_SOFT = 0.8
X_LIMIT = 1.0
#: 000's probe start: the issue's settings (pump gain, acceleration limit near g, capture 30°, centring, poles -10).
START_000 = dict(
    k=300.0,
    n=1.0,
    k_x=2.0,
    k_v=2.0,
    capture_angle=float(np.deg2rad(30.0)),
    E_coast=0.0,
    poles=(-9.0, -9.5, -10.0, -10.5),
)
SPREADS = {"m": 0.2, "l": 0.2}
SHARPNESS = 200.0
SETS_000 = (("near hanging", np.pi), ("150°", np.deg2rad(150.0)), ("90°", np.pi / 2), ("2 N push", None))
#: Sizes of the full run and of the quick one (the test suite's: it checks the pipeline and the document's
#: claims, every part at a few rollouts; the tuning's claims are the full run's).
SIZES = {
    False: dict(
        horizon=10.0,
        dt=2e-3,
        batch=32,
        test_batch=96,
        held_out=256,
        budget=5120,
        zo_nominal=80,
        search_robust=512,
        search_states=48,
        zo_robust=120,
        zo_other=40,
        draws=6,
        diag_horizons=(1.0, 2.5, 5.0, 7.5, 10.0),
        all_methods=True,
    ),
    True: dict(
        horizon=2.0,
        dt=4e-3,
        batch=4,
        test_batch=8,
        held_out=8,
        budget=16,
        zo_nominal=1,
        search_robust=4,
        search_states=4,
        zo_robust=1,
        zo_other=1,
        draws=2,
        diag_horizons=(2.0,),
        all_methods=False,
    ),
}


#: The study's tuning runs as published (README, docs): the last iterate of each method and no step control.
#: Its methods table compares the raw estimators on one budget; the guarded defaults of ``tune`` (the best
#: validated candidate, step control) would change what each method's row measures. Re-run it with the
#: defaults by setting this to ``{}``.
_AS_PUBLISHED = dict(keep="last", step_control=None)


def _cost(angle_index: int, position_index):
    """Time outside the cone plus a soft cart-rail penalty; smooth: the cone's indicator as a sigmoid."""
    import jax
    import jax.numpy as jnp

    cone = float(np.cos(np.deg2rad(CONE_DEG)))

    def cost(traj, smooth):
        th = traj.xs[..., angle_index]
        margin = jnp.cos(th) - cone
        away = jax.nn.sigmoid(-2000.0 * margin) if smooth else (margin <= 0).astype(th.dtype)
        integrand = away
        if position_index is not None:
            integrand = integrand + 10.0 * jax.nn.relu(jnp.abs(traj.xs[..., position_index]) - X_SOFT) ** 2
        return jnp.sum(0.5 * (integrand[..., 1:] + integrand[..., :-1]) * jnp.diff(traj.ts, axis=-1), axis=-1)

    return cost


def _near(centres, angle_index, n_states, rate_index):
    import jax
    import jax.numpy as jnp

    centres = jnp.asarray(centres)

    def sample(key, n):
        k1, k2 = jax.random.split(key)
        th = centres[jnp.arange(n) % centres.shape[0]] + jax.random.uniform(k1, (n,), minval=-0.1, maxval=0.1)
        w = jax.random.uniform(k2, (n,), minval=-0.3, maxval=0.3)
        return jnp.zeros((n, n_states)).at[:, angle_index].set(th).at[:, rate_index].set(w)

    return sample


def success() -> Upright:
    from pendjax.metrics import Upright

    return Upright(angle_tol=float(np.deg2rad(2.0)), rate_tol=0.5, window=0.5, position_limit=X_LIMIT)


def problem_000(quick: bool, plants: Any = None, saturation: str = "softplus") -> Problem:
    """000's swing-up problem; ``saturation``: the smooth limit's kind (:func:`pendjax.studies.common.smooth_limit`)."""
    import pendjax as pj
    from pendjax.studies.common import smooth_limit
    from pendjax.tune import FunctionObjective, Problem, SwingUpFamily

    z = SIZES[quick]
    plant = pj.preset("000")
    family = SwingUpFamily(plant, smooth_limit(saturation)(0.45, SHARPNESS), smoothing=pj.Smooth(SHARPNESS))
    return Problem(
        plant=plant,
        family=family,
        start=family.init(**START_000),
        initial_states=_near([np.pi, np.deg2rad(150.0), np.pi / 2], 1, 4, 3),
        objective=FunctionObjective(_cost(1, 0), label="time outside 5°"),
        plants=plants,
        horizon=z["horizon"],
        dt=z["dt"],
        batch=z["batch"],
        test_batch=z["test_batch"],
        success=success(),
        input_limit=0.45,
        name="swing-up hybrid on plant 000",
    )


# ---------------------------------------------------------------- held-out evaluation (hard, 1 ms)


def held_out_sets(
    n: int,
    angle_index: int,
    rate_index: int,
    n_states: int,
    names_angles: Sequence[tuple[str, float | None]],
    seed: int = 123,
) -> dict:
    """name -> (x0 (n, n_states), disturbance or None): the held-out starts, and pushes from upright."""
    import jax
    import jax.numpy as jnp

    import pendjax as pj

    key = jax.random.PRNGKey(seed)
    sets = {}
    for i, (name, angle) in enumerate(names_angles):
        k = jax.random.fold_in(key, i)
        if angle is None:
            mags = jnp.where(jnp.arange(n) % 2 == 0, 2.0, -2.0)
            push = pj.Pulse(mags, jax.random.uniform(k, (n,), minval=0.2, maxval=0.8), 0.01)
            sets[name] = (jnp.zeros((n, n_states)), push)
        else:
            k1, k2 = jax.random.split(k)
            x0 = (
                jnp.zeros((n, n_states))
                .at[:, angle_index]
                .set(angle + jax.random.uniform(k1, (n,), minval=-0.1, maxval=0.1))
                .at[:, rate_index]
                .set(jax.random.uniform(k2, (n,), minval=-0.3, maxval=0.3))
            )
            sets[name] = (x0, None)
    return sets


def _rollouts(plant, controller, sets, duration, plants) -> list:
    """The held-out sets' rollouts, hard at 1 ms: ``[(trajectories, [(name, rows), ...]), ...]``.

    Sets with and without pushes run as one batch, one compiled program instead of one per kind: the sets
    without a push get pulses of zero magnitude, whose force is the 0.0 a rollout without a disturbance
    adds: the same trajectories, bit for bit (checked against ``merge_sets = False``, one batch per set, on the
    quick run's sets: ts, xs and us byte-equal, nominal and perturbed plants).
    """
    import jax
    import jax.numpy as jnp

    import pendjax as pj

    kw = dict(duration=duration, dt=1e-3, save_every=10)

    def run(x0, **more):
        if plants is None:
            return pj.simulate_batch(plant, controller, x0, **kw, **more)
        return pj.simulate_batch(plants, controller, x0, plant_axis=0, **kw, **more)

    pushes = [push for _, push in sets.values() if push is not None]
    if not merge_sets or not pushes or len(sets) == 1:
        return [
            (run(x0) if push is None else run(x0, disturbance=push, disturbance_axis=0), [(name, slice(None))])
            for name, (x0, push) in sets.items()
        ]
    names = list(sets)
    sizes = [int(sets[k][0].shape[0]) for k in names]
    like = pushes[0]

    def members(push, n):
        if push is None:  # no push: a pulse of no force
            push = dataclasses.replace(like, magnitude=jnp.zeros(n), start=jnp.zeros(n))
        return jax.tree.map(lambda a: jnp.broadcast_to(jnp.asarray(a), (n,)), push)

    disturbance = jax.tree.map(lambda *a: jnp.concatenate(a), *[members(sets[k][1], n) for k, n in zip(names, sizes)])
    x0 = jnp.concatenate([sets[k][0] for k in names])
    if plants is not None:  # the same plants for every set
        if len(set(sizes)) != 1:
            raise ValueError(f"the held-out sets must have one size with batched plants, got {sizes}")
        tiled = jax.tree.map(lambda a: jnp.concatenate([a] * len(names)) if np.ndim(a) else a, plants)
        traj = pj.simulate_batch(tiled, controller, x0, plant_axis=0, disturbance=disturbance, disturbance_axis=0, **kw)
    else:
        traj = run(x0, disturbance=disturbance, disturbance_axis=0)
    rows = np.cumsum([0] + sizes)
    return [(traj, [(k, slice(int(rows[i]), int(rows[i + 1]))) for i, k in enumerate(names)])]


#: Run the held-out sets of one design as one batch (see :func:`_rollouts`); False: one batch per set.
merge_sets = True


def evaluate_sets(
    plant: Any,
    controller: Any,
    sets: dict,
    *,
    duration: float = 10.0,
    plants: Any = None,
    position_index: int = 0,
    criterion: Any = None,
) -> dict:
    """Per held-out set, hard at 1 ms: catch rate, time to catch (median of the caught), cart excursion, effort."""
    crit = success() if criterion is None else criterion
    out = {}
    for traj, parts in _rollouts(plant, controller, sets, duration, plants):
        ok_all = np.asarray(crit(traj, plant))
        t_all = np.asarray(crit.settling_time(traj, plant))
        xs_all, us_all = np.asarray(traj.xs), np.asarray(traj.us)
        for name, rows in parts:
            ok, t_catch, xs, us = ok_all[rows], t_all[rows], xs_all[rows], us_all[rows]
            excursion = (
                np.max(np.abs(xs[..., position_index]), axis=-1) if position_index is not None else np.zeros(len(ok))
            )
            out[name] = {
                "catch_rate": float(np.mean(ok)),
                "time_to_catch_s": float(np.median(t_catch[ok])) if ok.any() else None,
                "excursion_95_m": float(np.quantile(excursion[np.isfinite(excursion)], 0.95))
                if np.isfinite(excursion).any()
                else None,
                "effort": float(np.mean(np.sum(us**2, axis=(-2, -1)) * 1e-2)),
            }
    return out


# ---------------------------------------------------------------- 000: methods on one budget


def methods_000(quick: bool, progress: bool, saturation: str = "softplus") -> dict:
    import jax
    import optax

    from pendjax.tune import (
        Analytic,
        AntitheticSmoothing,
        ClippedMean,
        RobustAggregate,
        Schedule,
        perturb,
        search,
        tune,
    )

    problem = problem_000(quick, saturation=saturation)
    z = SIZES[quick]
    budget = z["budget"]
    B = problem.batch
    g_steps = max(2, budget // B)
    zo = AntitheticSmoothing(sigma=0.05, directions=4, hard=True)
    zo_steps = max(1, budget // zo.rollouts(B))
    third = max(1, g_steps // 3)
    H = problem.horizon
    runs = {
        "gradient": dict(gradient=Analytic()),
        "gradient + sharpness homotopy": dict(
            gradient=Analytic(),
            schedule=Schedule(sharpness=((0, SHARPNESS / 4), (third, SHARPNESS), (2 * third, SHARPNESS * 4))),
        ),
        "gradient + horizon curriculum": dict(
            gradient=Analytic(), schedule=Schedule(horizon=((0, 0.3 * H), (third, 0.6 * H), (2 * third, H)))
        ),
        "gradient + robust aggregation": dict(gradient=RobustAggregate(ClippedMean(3.0))),
        "zeroth order": dict(gradient=zo),
    }
    if not z["all_methods"]:
        # The quick run checks the pipeline: the schedules and the aggregation are tested on their own
        # (test_estimators), the hybrid's analytic gradient by the diagnosis and test_hybrid.
        runs = {"zeroth order": runs["zeroth order"]}
    out = {}
    for label, kw in runs.items():
        steps = zo_steps if label == "zeroth order" else g_steps
        t0 = time.perf_counter()
        r = tune(problem, optax.adam(0.02), steps=steps, eval_every=steps, **_AS_PUBLISHED, progress=progress, **kw)
        out[label] = {
            "result": r,
            "params": r.params,
            "rollouts": r.history[-1].get("rollouts", steps * B),
            "steps": steps,
            "wall_s": time.perf_counter() - t0,
            "test": r.test,
        }
    n_states = z["search_states"] if quick else 40
    t0 = time.perf_counter()
    cands = perturb(problem.start, max(2, budget // n_states), scale=_SEARCH_SCALE, key=jax.random.PRNGKey(3))
    found = search(problem, cands, n_states=n_states)
    x_test, p_test = problem.test_set()
    fam = problem.family
    out["search"] = {
        "params": found.best,
        "rollouts": found.rollouts,
        "steps": 1,
        "wall_s": time.perf_counter() - t0,
        "test": problem.evaluate(fam.build(found.best, False), fam.build(found.best, True), x_test, p_test),
    }
    return out


_SEARCH_SCALE = {"capture": 1.0, "poles": 1.5, "coast": 0.5, "log_k": 0.7, "log_n": 0.5, "log_kx": 0.8, "log_kv": 0.8}


@dataclasses.dataclass(frozen=True)
class _Found:
    """A searched design, read as the study reads a TuneResult (its controller and physical values)."""

    family: object
    params: object

    def controller(self, smooth: bool = False):
        return self.family.build(self.params, smooth)

    @property
    def physical(self) -> dict:
        return self.family.physical(self.params)


def tuned_000(quick: bool, progress: bool, methods: dict, saturation: str = "softplus") -> dict:
    """The nominal design (zeroth order from the start) and the robust one (search, then refinement).

    The quick run checks the pipeline at a fraction of the compiled programs: its nominal design is the
    methods' zeroth-order run (the same problem and steps) and its robust design the search's best.
    """
    import dataclasses as dc

    import jax
    import optax

    from pendjax.tune import AntitheticSmoothing, perturb, search, tune

    z = SIZES[quick]
    nominal = problem_000(quick, saturation=saturation)
    t0 = time.perf_counter()
    steps = z["zo_nominal"]
    if quick:
        nom = methods["zeroth order"]["result"]
    else:
        nom = tune(
            nominal,
            optax.adam(0.02),
            steps=steps,
            eval_every=steps,
            **_AS_PUBLISHED,
            progress=progress,
            gradient=AntitheticSmoothing(0.05, 4, hard=True),
        )
    t_nom = time.perf_counter() - t0
    robust = problem_000(quick, plants=SPREADS, saturation=saturation)
    t0 = time.perf_counter()
    cands = perturb(robust.start, z["search_robust"], scale=_SEARCH_SCALE, key=jax.random.PRNGKey(3))
    found = search(robust, cands, n_states=z["search_states"])
    steps = z["zo_robust"]
    if quick:
        rob = _Found(robust.family, found.best)
    else:
        rob = tune(
            dc.replace(robust, start=found.best, batch=48),
            optax.adam(0.02),
            steps=steps,
            eval_every=steps,
            **_AS_PUBLISHED,
            progress=progress,
            gradient=AntitheticSmoothing(0.05, 8, hard=True),
        )
    t_rob = time.perf_counter() - t0
    return {
        "nominal": nom,
        "robust": rob,
        "search_rollouts": found.rollouts,
        "wall_s": {"nominal": t_nom, "robust": t_rob},
    }


# ---------------------------------------------------------------- 003 and 004


def _other(quick: bool, progress: bool, which: str, saturation: str = "softplus") -> dict:
    """003's supervisor or 004's swing-up, tuned by zeroth order from the document's design, from near hanging."""
    import optax

    import pendjax as pj
    from pendjax.controllers import presets as P
    from pendjax.metrics import Upright
    from pendjax.studies.common import smooth_limit
    from pendjax.tune import (
        AntitheticSmoothing,
        FunctionObjective,
        LQRStabilizer,
        Problem,
        SwingUpFamily,
        WheelSwingUpFamily,
        tune,
    )

    limit = smooth_limit(saturation)
    if which == "003":
        plant = pj.preset("003")
        family = SwingUpFamily(plant, limit(1.0, SHARPNESS), stabilizer=LQRStabilizer(), smoothing=pj.Smooth(SHARPNESS))
        start = family.init(
            k=50.0,
            n=0.5,
            k_x=2.0,
            k_v=2.0,
            capture_angle=float(np.deg2rad(20.0)),
            E_coast=0.0,
            Q_diag=(1.0, 50.0, 1.0, 1.0),
            R_diag=(1.0,),
        )
        classical = {"document supervisor (k = 50, n = 0.5, 20°)": P.energy_swing_up_003()}
        # The rig's rail length is not given: no limit, the excursion is reported (the cost still pulls the
        # cart in beyond 0.8 m).
        angle, rate, position = 1, 3, 0
        crit = Upright(angle_tol=float(np.deg2rad(2.0)), rate_tol=0.5, window=0.5)
    else:
        plant = pj.preset("004")
        family = WheelSwingUpFamily(plant, limit(50.0, SHARPNESS), smoothing=pj.Smooth(SHARPNESS))
        start = family.init()
        classical = {
            "document swing-up (down poles 5 ± 8.65j, 5, 0)": P.swing_up_004().replace(saturation=pj.Clip(50.0))
        }
        angle, rate, position = 0, 2, None
        crit = Upright(angle_tol=float(np.deg2rad(2.0)), rate_tol=0.5, window=0.5)  # the wheel may keep turning
    z = SIZES[quick]
    problem = Problem(
        plant=plant,
        family=family,
        start=start,
        initial_states=_near([np.pi], angle, 4, rate),
        objective=FunctionObjective(_cost(angle, position), label="time outside 5°"),
        horizon=z["horizon"],
        dt=z["dt"],
        batch=z["batch"],
        test_batch=z["test_batch"],
        success=crit,
        baselines=classical,
        input_limit=family.limit.u_max,
        name=f"swing-up on plant {which}",
    )
    steps = z["zo_other"]
    t0 = time.perf_counter()
    result = tune(
        problem,
        optax.adam(0.02),
        steps=steps,
        eval_every=steps,
        **_AS_PUBLISHED,
        progress=progress,
        gradient=AntitheticSmoothing(0.05, 4, hard=True),
    )
    wall = time.perf_counter() - t0
    sets = held_out_sets(z["held_out"], angle, rate, 4, [("near hanging", np.pi)])
    designs = {**classical, "tuned": result.controller(False)}
    table = {
        label: evaluate_sets(plant, c, sets, duration=z["horizon"], position_index=position, criterion=crit)[
            "near hanging"
        ]
        for label, c in designs.items()
    }
    return {"plant": plant, "result": result, "wall_s": wall, "table": table}


def document_cases(designs: dict, duration: float) -> dict:
    """The 000 document's hybrid cases (doc_000's sweep: 90°, 150°, hanging + 0.1 N push, pushes at 0.5 s),
    for every design: caught (|θ| < 1° and slow over the last 0.5 s, as the sweep judges) or not."""
    import jax.numpy as jnp

    import pendjax as pj
    from pendjax.metrics import Upright
    from pendjax.studies.doc_000 import HYBRID_CASES

    plant = pj.preset("000")
    x0 = jnp.array([[0.0, np.deg2rad(c[1]), 0.0, 0.0] for c in HYBRID_CASES])
    push = pj.stack([pj.Pulse(c[2], c[3], c[4]) for c in HYBRID_CASES])
    crit = Upright(angle_tol=float(np.deg2rad(1.0)), rate_tol=0.1, window=0.5)
    out = {}
    for label, c in designs.items():
        traj = pj.simulate_batch(plant, c, x0, disturbance=push, disturbance_axis=0, duration=max(duration, 6.0))
        out[label] = {case[0]: bool(ok) for case, ok in zip(HYBRID_CASES, np.asarray(crit(traj, plant)))}
    return out


# ---------------------------------------------------------------- the run


def run(quick: bool = False, progress: bool = True, saturation: str = "softplus") -> dict:
    from pendjax.controllers import presets as P
    from pendjax.tune import RelativeSpread, diagnose

    t_start = time.perf_counter()
    z = SIZES[quick]
    problem = problem_000(quick, saturation=saturation)
    diag = diagnose(
        problem,
        draws=z["draws"],
        horizons=list(z["diag_horizons"]),
        sharpness=[] if quick else [SHARPNESS / 4, SHARPNESS, SHARPNESS * 4],
    )
    methods = methods_000(quick, progress, saturation)
    tuned = tuned_000(quick, progress, methods, saturation)
    plant = problem.plant
    sets = held_out_sets(z["held_out"], 1, 3, 4, SETS_000)
    perturbed = RelativeSpread(plant, SPREADS)(__import__("jax").random.PRNGKey(77), z["held_out"])
    designs = {
        "document hybrid (poles -10)": P.hybrid_000(-10.0),
        "start (the probe's settings)": problem.family.build(problem.start, False),
        "tuned": tuned["nominal"].controller(False),
        "tuned robust (±20 %)": tuned["robust"].controller(False),
    }
    duration = z["horizon"]
    nominal = {k: evaluate_sets(plant, c, sets, duration=duration) for k, c in designs.items()}
    # Every evaluation is another compiled program: the quick run judges only the tuned designs off-nominal.
    off = designs if not quick else {k: designs[k] for k in ("tuned", "tuned robust (±20 %)")}
    robust = {k: evaluate_sets(plant, c, sets, duration=duration, plants=perturbed) for k, c in off.items()}
    doc_cases = document_cases(
        designs if not quick else {k: designs[k] for k in ("document hybrid (poles -10)", "tuned")}, duration
    )
    return {
        "diagnosis": diag,
        "methods": methods,
        "tuned": tuned,
        "designs": designs,
        "nominal": nominal,
        "perturbed": robust,
        "sets": sets,
        "plant": plant,
        "document_cases": doc_cases,
        "other": {"003": _other(quick, progress, "003", saturation), "004": _other(quick, progress, "004", saturation)},
        "elapsed_s": time.perf_counter() - t_start,
    }


def findings(r: dict) -> list:
    out = []
    nom, per = r["nominal"], r["perturbed"]
    doc, t, tr = nom["document hybrid (poles -10)"], nom["tuned"], per["tuned robust (±20 %)"]
    cells = ", ".join(f"{k} {100 * doc[k]['catch_rate']:.0f} % → {100 * t[k]['catch_rate']:.1f} %" for k in doc)
    out.append(f"000 nominal, document hybrid → tuned (catch within 10 s, |x| ≤ 1 m, hard 0.45 N): {cells}.")
    cells = ", ".join(f"{k} {100 * tr[k]['catch_rate']:.1f} %" for k in tr)
    out.append(
        f"000 with rod mass and length off by up to ±20 %, the robust tuning catches: {cells} "
        f"(the nominal tuning: " + ", ".join(f"{100 * per['tuned'][k]['catch_rate']:.0f} %" for k in tr) + ")."
    )
    m = r["methods"]
    best = max(m, key=lambda k: (m[k]["test"]["success_rate"], -m[k]["test"]["objective_hard"]))
    out.append(
        "on one budget of rollouts from the same start, the best method is "
        + best
        + " ("
        + ", ".join(f"{k}: {100 * v['test']['success_rate']:.0f} %" for k, v in m.items())
        + " held-out success); "
        + (
            "the analytic gradient does not win here: the swing-up's loss is chaotic in the parameters "
            "(see the diagnosis)."
            if not best.startswith("gradient")
            else "an analytic-gradient method wins on this budget."
        )
    )
    out += [f"diagnosis at the start: {v}" for v in r["diagnosis"].verdicts]
    for which, v in r["other"].items():
        tab = v["table"]
        cl = next(k for k in tab if k != "tuned")
        a, b = tab[cl], tab["tuned"]
        out.append(
            f"{which}: tuned against {cl} from near hanging: catch {100 * b['catch_rate']:.0f} % vs "
            f"{100 * a['catch_rate']:.0f} %, median time to catch "
            f"{b['time_to_catch_s'] or float('nan'):.2f} s vs "
            f"{a['time_to_catch_s'] or float('nan'):.2f} s."
        )
    return out


def figures(r: dict, out: Path, quick: bool) -> None:
    import jax.numpy as jnp

    import pendjax as pj
    from pendjax import plots
    from pendjax.studies.common import animation

    plots.save_figure(
        plots.plot_diagnosis(
            r["diagnosis"], title="000 swing-up at the probe's settings: gradient health of the smooth loss"
        ),
        out / "diagnosis.png",
    )
    plant = r["plant"]
    x0 = jnp.array([0.0, np.pi - 0.05, 0.0, 0.1])
    labels = ["document hybrid (poles -10)", "start (the probe's settings)", "tuned"]
    trajs = [pj.simulate(plant, r["designs"][k], x0, duration=SIZES[quick]["horizon"]) for k in labels]
    # Fixed ranges: the document's hybrid runs the cart away (hundreds of metres), which would flatten the rest.
    fig = plots.plot_rollouts(
        pj.stack(trajs),
        plant,
        labels,
        input_label="F [N]",
        input_limit=0.45,
        angle_range_deg=(-400.0, 400.0),
        second_range=(-1.5, 1.5),
        title="000 from near hanging, |F| ≤ 0.45 N:\nthe document's hybrid runs away, the tuned hybrid catches",
    )
    plots.save_figure(fig, out / "swing_up_000.png")
    animation(
        out,
        "classical_vs_tuned.gif",
        trajs,
        plant,
        ["document hybrid", "probe's settings", "tuned hybrid"],
        quick=quick,
        title="000 swing-up from hanging, |F| ≤ 0.45 N",
        input_label="F [N]",
        duration=1.0 if quick else 8.0,
    )


def _methods_table(m) -> str:
    from pendjax.studies.common import markdown_table

    rows = [
        [
            k,
            v["rollouts"],
            v["steps"],
            f"{v['wall_s']:.0f}",
            f"{100 * v['test']['success_rate']:.1f}%",
            v["test"]["objective_hard"],
        ]
        for k, v in m.items()
    ]
    return markdown_table(
        [
            "method (000, nominal)",
            "rollouts",
            "steps",
            "wall [s]",
            "held-out success (hard)",
            "held-out objective (hard)",
        ],
        rows,
    )


def _sets_table(table) -> str:
    from pendjax.studies.common import markdown_table

    names = list(next(iter(table.values())))
    rows = []
    for design, row in table.items():
        rows.append(
            [design]
            + [f"{100 * row[n]['catch_rate']:.1f}%" for n in names]
            + [
                f"{row[names[0]]['time_to_catch_s']:.2f}" if row[names[0]]["time_to_catch_s"] else "—",
                f"{row[names[0]]['excursion_95_m']:.2f}" if row[names[0]]["excursion_95_m"] is not None else "—",
            ]
        )
    return markdown_table(
        ["design"]
        + [f"caught: {n}" for n in names]
        + [f"time to catch from {names[0]} [s]", "cart excursion (95 %) [m]"],
        rows,
    )


def main(argv: Sequence[str] | None = None) -> dict:
    from pendjax.studies.common import begin, write_outputs

    args = begin("swing_up", __doc__, argv)
    r = run(args.quick, progress=not args.no_progress, saturation=args.saturation)
    found = findings(r)
    other = "".join(
        f"\n## {which}\n\n" + _sets_table({k: {"near hanging": v} for k, v in o["table"].items()})
        for which, o in r["other"].items()
    )
    from pendjax.studies.common import markdown_table

    cases = r["document_cases"]
    names = list(next(iter(cases.values())))
    t_cases = markdown_table(
        ["design"] + names, [[k] + ["holds" if v[n] else "falls" for n in names] for k, v in cases.items()]
    )
    text = (
        "# Swing-up and catch, tuned (held out, hard limits, dt = 1 ms)\n\n## 000, the document's hybrid cases\n\n"
        + t_cases
        + "\n## 000, nominal plant\n\n"
        + _sets_table(r["nominal"])
        + "\n## 000, rod mass and length off by up to ±20 %\n\n"
        + _sets_table(r["perturbed"])
        + "\n## Methods on one budget\n\n"
        + _methods_table(r["methods"])
        + "\n"
        + r["diagnosis"].text()
        + other
        + "\n## Tuned parameters\n\n"
        + f"- 000: {r['tuned']['nominal'].physical}\n- 000 robust: {r['tuned']['robust'].physical}\n"
        + "".join(f"- {w}: {o['result'].physical}\n" for w, o in r["other"].items())
        + "\n## Findings\n\n"
        + "\n".join(f"- {f}" for f in found)
        + "\n"
    )
    print(text)
    out = args.out
    methods = {k: {kk: vv for kk, vv in v.items() if kk not in ("result", "params")} for k, v in r["methods"].items()}
    write_outputs(
        out,
        "swing_up",
        config={
            "start_000": START_000,
            "spreads": SPREADS,
            "sharpness": SHARPNESS,
            "saturation": args.saturation,
            "cone_deg": CONE_DEG,
            "x_limit_m": X_LIMIT,
        },
        text=text,
        quick=args.quick,
        summary={
            "nominal": r["nominal"],
            "perturbed": r["perturbed"],
            "methods": methods,
            "document_cases": r["document_cases"],
            "diagnosis": r["diagnosis"].to_dict(),
            "tuned": {
                "000": r["tuned"]["nominal"].physical,
                "000 robust": r["tuned"]["robust"].physical,
                **{w: o["result"].physical for w, o in r["other"].items()},
            },
            "other": {w: o["table"] for w, o in r["other"].items()},
            "findings": found,
            "elapsed_s": r["elapsed_s"],
        },
    )
    figures(r, out, args.quick)
    print(f"wrote {out}/table.md, summary.json, diagnosis.png, swing_up_000.png and classical_vs_tuned.gif")
    return {**r, "findings": found, "out": out}


if __name__ == "__main__":
    main(sys.argv[1:])
