"""Double inverted pendulum on a cart: LQR weights tuned against Bryson's rule and pole placement.

A plant that no source document has, built from pendjax's plant protocol
(:class:`~pendjax.plants.DoublePendulumCart`, six states, both links judged
for success) and put through the same object-first tuning engine as the
documents' plants: the log-diagonal LQR weights are tuned by gradient
descent through the Riccati solution (implicit gradients, softplus
saturation) from Bryson's rule, on initial link angles uniform in ±4°
(both links, independently) under a 40 N force limit. Every design is then
judged on held-out initial states with the hard limit: Bryson's rule
(``Q_ii = 1/x_i,max²``, ``R = 1/u_max²``, the start), ``Q = I, R = 1``, and
pole placement with the six closed-loop poles at -3, -4, ..., -8.
Objective: ITAE of ``√(x² + θ1² + θ2²)`` over 3 s. Success: both links
within 2° of upright and slower than 0.5 rad/s over the last 0.5 s.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from pendjax.tune import Problem

U_MAX = 40.0
BOX_DEG = 4.0
POLES = (-3.0, -4.0, -5.0, -6.0, -7.0, -8.0)
#: Bryson's maxima: cart 0.5 m, link angles the box, rates 1 rad/s (or m/s).
X_MAX = (0.5, np.deg2rad(BOX_DEG), np.deg2rad(BOX_DEG), 1.0, 1.0, 1.0)


def bryson() -> dict:
    return {"Q_diag": [1.0 / v**2 for v in X_MAX], "R_diag": [1.0 / U_MAX**2]}


def problem(quick: bool, test_seed: int = 1, saturation: str = "softplus") -> Problem:
    """The tuning problem, as objects: plant, LQR family from Bryson's rule, box of link angles, baselines.

    ``saturation``: the family's smooth limit (:func:`pendjax.studies.common.smooth_limit`; the softplus clip).
    """
    import pendjax as pj
    from pendjax.design import lqr, place
    from pendjax.studies.common import smooth_limit
    from pendjax.tune import Box, LQRFamily, Objective, Problem

    plant = pj.preset("double_pendulum")
    A, B = pj.linearize(plant)
    family = LQRFamily(plant, limit=smooth_limit(saturation)(U_MAX))
    th = float(np.deg2rad(BOX_DEG))
    sat = pj.Clip(U_MAX)
    baselines = {
        "Q = I, R = 1": pj.StateFeedback(K=lqr(A, B, np.eye(6), np.eye(1)).K, saturation=sat),
        "poles -3 … -8": pj.StateFeedback(K=place(A, B, np.array(POLES)), saturation=sat),
    }
    return Problem(
        plant=plant,
        family=family,
        start=family.init(**bryson()),
        initial_states=Box((0.0, -th, -th, 0.0, 0.0, 0.0), (0.0, th, th, 0.0, 0.0, 0.0)),
        objective=Objective(kind="itae"),
        horizon=3.0,
        batch=16 if quick else 32,
        test_batch=64 if quick else 256,
        test_seed=test_seed,
        baselines=baselines,
        input_limit=U_MAX,
        name="LQR weights on the double pendulum",
    )


def run(quick: bool = False, progress: bool = True, saturation: str = "softplus") -> dict:
    import pendjax as pj
    from pendjax.tune import default_optimizer, tune
    from pendjax.tune.report import compare

    start = time.perf_counter()
    prob = problem(quick, saturation=saturation)
    steps = 40 if quick else 200
    # lr 0.02: larger steps reach gains that the 40 N limit turns unstable from the corners of the box,
    # and a batch that contains such a start sends the descent far off (lr 0.04 did, in a trial run).
    result = tune(prob, default_optimizer(steps, lr=0.02), steps=steps, eval_every=steps // 4, progress=progress)
    comparison = compare(result)
    metrics = {
        "tuned": comparison["tuned"]["metrics"],
        "Bryson's rule (start)": comparison["classical (start)"]["metrics"],
        "poles -3 … -8": comparison["poles -3 … -8"]["metrics"],
        "Q = I, R = 1": comparison["Q = I, R = 1"]["metrics"],
    }
    A, B = pj.linearize(prob.plant)
    gains = {
        "tuned": np.asarray(prob.family.gain(result.params)),
        "Bryson's rule (start)": np.asarray(prob.family.gain(prob.start)),
        **{label: np.asarray(d.hard.K) for label, d in prob.baselines.items()},
    }
    closed = {
        label: np.sort_complex(np.linalg.eigvals(np.asarray(A) - np.asarray(B) @ K)) for label, K in gains.items()
    }
    return {
        "problem": prob,
        "result": result,
        "metrics": metrics,
        "gains": gains,
        "closed_loop_poles": closed,
        "open_loop_poles": np.sort(np.linalg.eigvals(np.asarray(A)).real),
        "elapsed_s": time.perf_counter() - start,
    }


def findings(r: dict) -> list[str]:
    from pendjax.studies.common import verdicts

    out = verdicts(r["metrics"])
    m = r["metrics"]
    slowest = {k: float(np.max(v.real)) for k, v in r["closed_loop_poles"].items()}
    b = "Bryson's rule (start)"
    out.append(
        f"The tuned weights put the slowest closed-loop pole at {slowest['tuned']:.2f} s⁻¹ (Bryson's rule "
        f"{slowest[b]:.2f}, the placed poles -3) and use the limit "
        f"{100 * m['tuned']['time_saturated']:.1f} % of the time (Bryson {100 * m[b]['time_saturated']:.1f} %)."
    )
    return out


def _hardest(r):
    """The held-out start on which Bryson's rule does worst, and every design's hard rollout from it."""
    import jax
    import jax.numpy as jnp

    prob = r["problem"]
    x_test, _ = prob.test_set()
    start = prob.family.build(prob.start, False)
    costs = prob.objective.per_trajectory(prob.rollouts(start, x_test), False)
    x0 = x_test[int(jnp.argmax(jnp.where(jnp.isfinite(costs), costs, -jnp.inf)))]
    designs = {
        "tuned": r["result"].controller(False),
        "Bryson's rule (start)": start,
        "poles -3 … -8": prob.baselines["poles -3 … -8"].hard,
    }
    trajs = {k: prob.rollouts(c, x0[None]) for k, c in designs.items()}
    return x0, {k: jax.tree.map(lambda a: a[0], t) for k, t in trajs.items()}


def figures(r: dict, out: Path, quick: bool) -> None:
    import pendjax as pj
    from pendjax import plots
    from pendjax.studies.common import animation

    prob = r["problem"]
    x0, trajs = _hardest(r)
    fig = plots.plot_rollouts(
        pj.stack(list(trajs.values())),
        prob.plant,
        list(trajs),
        input_limit=U_MAX,
        input_label="F [N]",
        title=f"double pendulum, |F| ≤ 40 N, from θ1 = {np.rad2deg(float(x0[1])):.1f}°, "
        f"θ2 = {np.rad2deg(float(x0[2])):.1f}°\n(the held-out start hardest for Bryson's rule)",
    )
    plots.save_figure(fig, out / "double_pendulum.png")
    animation(
        out,
        "classical_vs_tuned.gif",
        list(trajs.values()),
        prob.plant,
        list(trajs),
        quick=quick,
        title="double pendulum on a cart, |F| ≤ 40 N",
        input_label="F [N]",
        duration=1.0 if quick else 3.0,
    )


def main(argv: Sequence[str] | None = None) -> dict:
    from pendjax.studies.common import begin, markdown_table, metrics_table, write_outputs

    args = begin("double_pendulum", __doc__, argv)
    r = run(args.quick, progress=not args.no_progress, saturation=args.saturation)
    t1 = metrics_table(r["metrics"])
    t2 = markdown_table(
        ["design", "K (x, θ1, θ2, ẋ, θ̇1, θ̇2)", "slowest closed-loop pole"],
        [
            [k, ", ".join(f"{v:.4g}" for v in np.ravel(K)), f"{np.max(r['closed_loop_poles'][k].real):.3g}"]
            for k, K in r["gains"].items()
        ],
    )
    q = r["result"].physical
    found = findings(r)
    text = (
        "# Double inverted pendulum on a cart (held out, hard 40 N limit)\n\n"
        f"Open-loop poles: {', '.join(f'{p:.3g}' for p in r['open_loop_poles'])}. "
        f"θ1, θ2 uniform in ±{BOX_DEG:g}°.\n\n"
        + t1
        + "\n## Gains\n\n"
        + t2
        + "\nTuned weights: Q = diag("
        + ", ".join(f"{v:.3g}" for v in q["Q_diag"])
        + f"), R = {q['R_diag'][0]:.3g}.\n\n## Findings\n\n"
        + "\n".join(f"- {f}" for f in found)
        + "\n"
    )
    print(text)
    out = args.out
    prob = r["problem"]
    write_outputs(
        out,
        "double_pendulum",
        config={
            "u_max": U_MAX,
            "saturation": args.saturation,
            "box_deg": BOX_DEG,
            "poles": list(POLES),
            "bryson": bryson(),
            "problem": prob.fingerprint(),
        },
        text=text,
        quick=args.quick,
        summary={
            "metrics": r["metrics"],
            "tuned": q,
            "gains": {k: np.ravel(v) for k, v in r["gains"].items()},
            "open_loop_poles": r["open_loop_poles"],
            "findings": found,
            "elapsed_s": r["elapsed_s"],
            "history": r["result"].history,
        },
    )
    figures(r, out, args.quick)
    print(f"wrote {out}/table.md, summary.json, double_pendulum.png and classical_vs_tuned.gif")
    return {**r, "findings": found, "out": out}


if __name__ == "__main__":
    main(sys.argv[1:])
