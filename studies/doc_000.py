"""000: pole placement and bang-bang on the cart-rod, the document's sweep, then poles tuned per range.

Part 1 reproduces the document's experiments in two batched calls, under
its 0.45 N hard limit: the pole-placement stabiliser with all four poles at
``s`` for ``s`` in -1 … -20 from 5° and 30°, and the hybrid controller
(bang-bang outside ±30°, the same stabiliser inside) from 90°, 150° and
hanging with a 0.1 N push, and from upright under 10 ms pushes of 0.1, 1
and 2 N (the document does not give the push length).

Part 2 tunes the four poles by gradient descent (smooth saturation, the
ITAE of ``sqrt(x² + θ²)``, initial angles drawn in a range) for each of two
initial-angle ranges and once for the whole range, each starting from the
document's best fixed poles for that range, and validates every tuned
design against the document's fixed designs (-10, -12, -15) on held-out
initial angles under the hard limit. The closed loop is odd-symmetric
(linear gain, symmetric limit), so ranges of positive angles stand for
their mirror images.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

POLES = (-1.0, -5.0, -10.0, -12.0, -15.0, -18.0, -20.0)
#: The document's best fixed designs: -10 overall and at 1 N pushes, -12 at 30°, -15 at 90°.
DOC_BEST = (-10.0, -12.0, -15.0)
U_MAX = 0.45
LINEAR_ANGLES = (5.0, 30.0)
#: Hybrid cases: (label, initial angle in degrees, push magnitude N, push start s, push length s).
HYBRID_CASES = (
    ("90°", 90.0, 0.0, 0.0, 0.01),
    ("150°", 150.0, 0.0, 0.0, 0.01),
    ("180° + 0.1 N push", 180.0, 0.1, 0.0, 0.1),
    ("push 0.1 N", 0.0, 0.1, 0.5, 0.01),
    ("push 1 N", 0.0, 1.0, 0.5, 0.01),
    ("push 2 N", 0.0, 2.0, 0.5, 0.01),
)
#: Tuning ranges of the initial angle, degrees.
RANGES = {"0–15°": (0.0, 15.0), "15–30°": (15.0, 30.0), "0–30°": (0.0, 30.0)}
WHOLE = "0–30°"
ORDERED = f"tuned for {WHOLE}, spread start (ordered poles)"


def sweep(quick: bool) -> dict:
    """The document's sweep: pole placement from 5°/30°, the hybrid from large angles and under pushes."""
    import pendjax as pj
    from pendjax import metrics
    from pendjax.controllers import presets as P
    from pendjax.plants import THETA, THETA_DOT, cartpole_000

    plant = cartpole_000()
    duration = 4.0 if quick else 6.0
    dt = 1e-3
    window = 500

    pp_cases = [(s, deg) for s in POLES for deg in LINEAR_ANGLES]
    pp = pj.simulate_batch(
        plant,
        pj.stack([P.pole_placement_000(s) for s, _ in pp_cases]),
        jnp.array([[0.0, np.deg2rad(d), 0.0, 0.0] for _, d in pp_cases]),
        controller_axis=0,
        x0_axis=0,
        duration=duration,
        dt=dt,
    )
    hy_cases = [(s, c) for s in POLES for c in HYBRID_CASES]
    hy = pj.simulate_batch(
        plant,
        pj.stack([P.hybrid_000(s) for s, _ in hy_cases]),
        jnp.array([[0.0, np.deg2rad(c[1]), 0.0, 0.0] for _, c in hy_cases]),
        disturbance=pj.stack([pj.Pulse(c[2], c[3], c[4]) for _, c in hy_cases]),
        controller_axis=0,
        x0_axis=0,
        disturbance_axis=0,
        duration=duration,
        dt=dt,
    )

    def outcome(traj):
        theta = metrics.wrap_angle(traj.xs[..., THETA])
        ok = metrics.upright_at_end(traj.xs, THETA, THETA_DOT, angle_tol=np.deg2rad(1.0), rate_tol=0.1, window=window)
        return np.asarray(ok), np.asarray(metrics.settling_time(traj.ts, theta, np.deg2rad(1.0)))

    ok_pp, settle_pp = outcome(pp)
    ok_hy, settle_hy = outcome(hy)
    cells = {}
    for i, (s, deg) in enumerate(pp_cases):
        cells[(s, f"{deg:g}°")] = (bool(ok_pp[i]), float(settle_pp[i]))
    for i, (s, c) in enumerate(hy_cases):
        cells[(s, c[0])] = (bool(ok_hy[i]), float(settle_hy[i]))
    return {
        "cells": cells,
        "pp": pp,
        "pp_cases": pp_cases,
        "hy": hy,
        "hy_cases": hy_cases,
        "plant": plant,
        "duration": duration,
        "dt": dt,
    }


def _config(lo_deg, hi_deg, init_pole, quick, seed=0, test_seed=1, ordered=False, saturation="softplus"):
    """The pole tuning of a range. ``ordered``: the symmetry-breaking parametrisation from poles spread by 1 s⁻¹
    (the document's own spread, 0.002, leaves the four gradients equal, so the poles stay together).
    ``saturation``: the smooth limit's kind (``--saturation``)."""
    from pendjax.tune import TuneConfig

    lo, hi = np.deg2rad(lo_deg), np.deg2rad(hi_deg)
    spread = 1.0 if ordered else 0.002
    init = [init_pole + spread * (1.5 - i) if ordered else init_pole - spread * i for i in range(4)]
    return TuneConfig(
        plant="000",
        family="poles",
        init={"poles": init},
        family_args={"pole_kind": "ordered"} if ordered else {},
        x0_low=(0.0, lo, 0.0, 0.0),
        x0_high=(0.0, hi, 0.0, 0.0),
        u_max=U_MAX,
        saturation=saturation,
        horizon=1.5 if quick else 2.0,
        batch=16 if quick else 64,
        test_batch=64 if quick else 256,
        steps=12 if quick else 60,
        lr=0.2,
        eval_every=1000,
        checkpoint_every=1000,
        seed=seed,
        test_seed=test_seed,
    )


def tuning(quick: bool, progress: bool, saturation: str = "softplus") -> dict:
    """Poles tuned per range and for the whole range, each validated against the document's fixed designs."""
    from pendjax.controllers import presets as P
    from pendjax.studies.common import held_out
    from pendjax.tune import tune

    classical = {f"poles at {s:g}": P.pole_placement_000(s) for s in DOC_BEST}
    tuned, starts = {}, {}
    for name, (lo, hi) in RANGES.items():
        # Start from whichever fixed design does best on a training draw (never the held-out set).
        probe = _config(lo, hi, -10.0, quick, test_seed=99, saturation=saturation).problem()
        scores = held_out(probe, classical)
        start = min(DOC_BEST, key=lambda s: scores[f"poles at {s:g}"]["objective_hard"])
        starts[name] = start
        tuned[name] = tune(_config(lo, hi, start, quick, saturation=saturation), progress=progress)
    # The whole range again, from spread poles with the ordered parametrisation: the document's start keeps
    # the four poles equal (equal gradients), so the four-parameter family has been tuning one number.
    ordered = tune(
        _config(*RANGES[WHOLE], starts[WHOLE], quick, ordered=True, saturation=saturation), progress=progress
    )
    table = {}
    for name, (lo, hi) in RANGES.items():
        problem = _config(lo, hi, -10.0, quick, saturation=saturation).problem()
        designs = {f"tuned for {name}": tuned[name].controller(smooth=False)}
        if name != WHOLE:
            designs[f"tuned for {WHOLE}"] = tuned[WHOLE].controller(smooth=False)
        else:
            designs[ORDERED] = ordered.controller(smooth=False)
        designs.update(classical)
        table[name] = held_out(problem, designs)
    return {"tuned": tuned, "ordered": ordered, "starts": starts, "table": table}


def run(quick: bool = False, progress: bool = True, saturation: str = "softplus") -> dict:
    start = time.perf_counter()
    sw = sweep(quick)
    t_sweep = time.perf_counter() - start
    tu = tuning(quick, progress, saturation)
    return {"sweep": sw, "tuning": tu, "elapsed_sweep_s": t_sweep, "elapsed_s": time.perf_counter() - start}


def _sweep_table(cells) -> str:
    from pendjax.studies.common import markdown_table

    columns = [f"{d:g}°" for d in LINEAR_ANGLES] + [c[0] for c in HYBRID_CASES]

    def cell(s, c):
        ok, settle = cells[(s, c)]
        if not ok:
            return "falls"
        return "holds" if c.startswith("push") else f"{settle:.2f} s"

    rows = [[f"{s:g}"] + [cell(s, c) for c in columns] for s in POLES]
    return markdown_table(["poles at"] + columns, rows)


def _relative(new, old) -> str:
    rel = 100 * (1 - new / old)
    if abs(rel) < 0.5:
        return "the same"
    return f"{abs(rel):.0f} % {'lower' if rel > 0 else 'higher'}"


def _tuning_table(table) -> str:
    from pendjax.studies.common import markdown_table

    rows = []
    for name, m in table.items():
        for label, v in m.items():
            rows.append(
                [name, label, v["objective_hard"], f"{100 * v['success_rate']:.0f}%", v["cvar90_hard"], v["effort"]]
            )
    return markdown_table(
        ["θ0 range", "design", "held-out ITAE (hard)", "success", "worst 10 %", "effort ∫F² dt"], rows
    )


def findings(sw_cells: dict[tuple[float, str], tuple[bool, float]], tu: dict[str, Any]) -> list[str]:
    ok = {k: v[0] for k, v in sw_cells.items()}
    settle = {k: v[1] for k, v in sw_cells.items()}
    at30 = [p for p in POLES if ok[(p, "30°")]]
    best30 = min(at30, key=lambda p: settle[(p, "30°")]) if at30 else None
    out = [
        f"document: poles at -1 fail from 30°. here: {'fail' if not ok[(-1.0, '30°')] else 'succeed'}.",
        f"document: -10 and -12 do well from 30°, -12 best. here: -10 {'holds' if ok[(-10.0, '30°')] else 'falls'}, "
        f"-12 {'holds' if ok[(-12.0, '30°')] else 'falls'}; fastest settling from 30° at {best30}.",
        "document: the fastest poles lose control from 30°. here "
        + ", ".join(f"{p:g} {'holds' if ok[(p, '30°')] else 'falls'}" for p in (-15.0, -18.0, -20.0))
        + ".",
        f"document: the hybrid succeeds from 90° (best at -15). here it falls from 90° for "
        f"{sum(not ok[(p, '90°')] for p in POLES)} of {len(POLES)} pole sets: 0.45 N exceeds the rod's "
        "weight and bang-bang pumps it past the upright energy within one swing, so it arrives too fast "
        "to be caught (the model follows the document's parameters; we could not find what differs).",
        f"document: from 150° and from hanging + push the rod revolves continuously. here from 150° "
        f"{sum(not ok[(p, '150°')] for p in POLES)}, from 180° + push "
        f"{sum(not ok[(p, '180° + 0.1 N push')] for p in POLES)} of {len(POLES)} fall.",
        f"document: 0.1 N pushes are handled, -10 is best at 1 N, nothing survives 2 N. here 0.1 N: "
        f"{sum(ok[(p, 'push 0.1 N')] for p in POLES)} hold, 1 N: {sum(ok[(p, 'push 1 N')] for p in POLES)} hold, "
        f"2 N: {sum(ok[(p, 'push 2 N')] for p in POLES)} hold (-10 survives up to 2.01 N: `pendjax study run robustness`).",
    ]
    from pendjax.studies.common import beats

    for name, m in tu["table"].items():
        label = f"tuned for {name}"
        fixed = [k for k in m if k.startswith("poles at")]
        best = min(fixed, key=lambda k: m[k]["objective_hard"])
        won = beats(m, label, best)
        t, b = m[label]["objective_hard"], m[best]["objective_hard"]
        out.append(
            f"range {name}: the design tuned for it {'beats' if won else 'does NOT beat'} the best fixed "
            f"design there ({best}) on held-out hard ITAE, {t:.4g} vs {b:.4g} ({_relative(t, b)}), "
            f"success {100 * m[label]['success_rate']:.0f} % vs {100 * m[best]['success_rate']:.0f} %, "
            f"effort {m[label]['effort']:.3g} vs {m[best]['effort']:.3g}."
        )
        if name != WHOLE:
            w = m[f"tuned for {WHOLE}"]["objective_hard"]
            out.append(
                f"range {name}: the single design tuned for {WHOLE} scores {w:.4g} there; the specialised "
                f"one is {_relative(t, w)}."
            )
    m = tu["table"][WHOLE]
    o, e = m[ORDERED], m[f"tuned for {WHOLE}"]
    spread = np.ptp([complex(p).real for p in tu["ordered"].physical["poles"]])
    out.append(
        f"from the document's start (poles 0.002 apart) the four poles move together and end equal; from "
        f"poles spread by 1 s⁻¹ with the ordered parametrisation they end {spread:.2f} s⁻¹ apart, with "
        f"held-out ITAE {o['objective_hard']:.4g} against {e['objective_hard']:.4g} "
        f"({_relative(o['objective_hard'], e['objective_hard'])}): "
        + (
            "the extra freedom buys little here."
            if abs(o["objective_hard"] / e["objective_hard"] - 1) < 0.05
            else "the spread start finds a better design."
            if o["objective_hard"] < e["objective_hard"]
            else "the spread start ends in a worse design: on this objective the equal poles were not "
            "a trap that spreading escapes."
        )
    )
    out.append(
        "larger angles are not tuned here: the pole family cannot change the bang-bang phase that "
        "loses the rod from 90° and beyond (the swing_up study tunes the whole hybrid)."
    )
    return out


def figures(result: dict[str, Any], out: Path, quick: bool) -> None:
    import matplotlib
    from matplotlib.figure import Figure

    from pendjax import plots
    from pendjax.plants import THETA
    from pendjax.studies.common import animation

    sw = result["sweep"]
    idx = [i for i, (_, d) in enumerate(sw["pp_cases"]) if d == 30.0]
    sub = jax.tree.map(lambda a: a[jnp.array(idx)], sw["pp"])
    fig = plots.plot_rollouts(
        sub,
        sw["plant"],
        [f"poles at {sw['pp_cases'][i][0]:g}" for i in idx],
        title=f"000 cart-rod from θ0 = 30°, |F| ≤ {U_MAX} N (falling rollouts leave the axes)",
        input_label="F [N]",
        input_limit=U_MAX,
        angle_range_deg=(-48, 48),
        second_range=(-0.6, 0.6),
    )
    plots.save_figure(fig, out / "sweep_30deg.png")

    # The hybrid from 90° and from hanging: the angle unwrapped, so revolutions show as ramps.
    fig = Figure(figsize=(8.0, 3.4), layout="constrained")
    axes = fig.subplots(1, 2, sharey=True)
    colours = matplotlib.colormaps["viridis"](np.linspace(0, 0.9, len(POLES)))
    for ax, case in zip(axes, ("90°", "180° + 0.1 N push")):
        for j, (s, c) in enumerate(sw["hy_cases"]):
            if c[0] == case:
                ax.plot(
                    sw["hy"].ts[j],
                    np.rad2deg(np.asarray(sw["hy"].xs[j, :, THETA])) / 360.0,
                    color=colours[POLES.index(s)],
                    lw=1.2,
                    label=f"poles at {s:g}",
                )
        ax.set_title(f"hybrid from {case}", fontsize=10)
        ax.set_xlabel("t [s]")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("θ [revolutions] (0 = upright)")
    axes[1].legend(fontsize=7, ncol=2, loc="best")
    fig.suptitle("000 bang-bang + pole placement, |F| ≤ 0.45 N: the rod whirls instead of being caught", fontsize=10)
    plots.save_figure(fig, out / "hybrid_large_angles.png")

    # Held-out ITAE of every design per range, as bars.
    table = result["tuning"]["table"]
    fig = Figure(figsize=(7.5, 3.6), layout="constrained")
    ax = fig.subplots()
    names = list(table)
    labels = ["tuned for the range", f"tuned for {WHOLE}"] + [f"poles at {s:g}" for s in DOC_BEST]
    width = 0.8 / len(labels)
    for k, label in enumerate(labels):
        vals = []
        for name in names:
            key = f"tuned for {name}" if label == "tuned for the range" else label
            vals.append(table[name][key]["objective_hard"] if key in table[name] else np.nan)
        ax.bar(np.arange(len(names)) + (k - len(labels) / 2 + 0.5) * width, vals, width, label=label)
    ax.set_xticks(np.arange(len(names)), [f"θ0 in {n}" for n in names])
    ax.set_yscale("log")
    ax.set_ylabel("held-out ITAE of √(x²+θ²) [s²] (log)")
    ax.set_title("000: tuned poles against the document's fixed poles (hard 0.45 N limit)", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, axis="y")
    plots.save_figure(fig, out / "tuned_vs_fixed.png")

    # Classical and tuned side by side from the same held-out 28° start.
    import pendjax as pj
    from pendjax.controllers import presets as P

    plant = sw["plant"]
    x0 = jnp.array([0.0, np.deg2rad(28.0), 0.0, 0.0])
    tuned = result["tuning"]["tuned"][WHOLE].controller(smooth=False)
    designs = {
        "poles at -10 (document)": P.pole_placement_000(-10.0),
        f"tuned for {WHOLE}": tuned,
        "poles at -1 (document)": P.pole_placement_000(-1.0),
    }
    trajs = [pj.simulate(plant, c, x0, duration=3.0) for c in designs.values()]
    animation(
        out,
        "classical_vs_tuned.gif",
        trajs,
        plant,
        list(designs),
        quick=quick,
        title="000 cart-rod from 28°, |F| ≤ 0.45 N",
        input_label="F [N]",
        duration=1.0 if quick else 3.0,
    )


def main(argv: Sequence[str] | None = None) -> dict:
    from pendjax.studies.common import begin, write_outputs

    args = begin("doc_000", __doc__, argv)
    result = run(quick=args.quick, progress=not args.no_progress, saturation=args.saturation)
    sw, tu = result["sweep"], result["tuning"]
    found = findings(sw["cells"], tu)
    text = (
        "# 000: pole placement and bang-bang, |F| ≤ 0.45 N\n\n"
        f"## The document's sweep\n\nSettling time to |θ| < 1° (or 'falls'), {sw['duration']:g} s rollouts at "
        f"dt = {sw['dt'] * 1e3:g} ms, {len(sw['pp_cases']) + len(sw['hy_cases'])} cases in two batched calls "
        f"({result['elapsed_sweep_s']:.1f} s including compilation). 5° and 30°: pole placement; the rest: "
        "the hybrid (10 ms pushes from upright at t = 0.5 s).\n\n"
        + _sweep_table(sw["cells"])
        + "\n## Poles tuned per initial-angle range\n\n"
        + "Starting points (best fixed design on a training draw): "
        + ", ".join(f"{k}: {v:g}" for k, v in tu["starts"].items())
        + ". Tuned poles: "
        + "; ".join(
            f"{k}: " + ", ".join(f"{complex(p).real:.2f}" for p in r.physical["poles"]) for k, r in tu["tuned"].items()
        )
        + f"; {WHOLE} from a spread start (ordered): "
        + ", ".join(f"{complex(p).real:.2f}" for p in tu["ordered"].physical["poles"])
        + ".\n\n"
        + _tuning_table(tu["table"])
        + "\n## Findings\n\n"
        + "\n".join(f"- {f}" for f in found)
        + "\n"
    )
    print(text)
    out = args.out
    config = {
        "poles": POLES,
        "u_max_N": U_MAX,
        "linear_angles_deg": LINEAR_ANGLES,
        "hybrid_cases": HYBRID_CASES,
        "ranges_deg": RANGES,
        "duration_s": sw["duration"],
        "dt_s": sw["dt"],
        "tune": {
            k: _config(*RANGES[k], tu["starts"][k], args.quick, saturation=args.saturation).to_dict() for k in RANGES
        },
    }
    summary = {
        "sweep": [
            {"pole": s, "case": c, "upright": v[0], "settling_s": v[1] if v[0] else None}
            for (s, c), v in sw["cells"].items()
        ],
        "tuning": {name: {label: m for label, m in rows.items()} for name, rows in tu["table"].items()},
        "tuned": {k: r.physical for k, r in tu["tuned"].items()},
        "tuned_ordered": tu["ordered"].physical,
        "starts": tu["starts"],
        "findings": found,
        "elapsed_s": result["elapsed_s"],
    }
    write_outputs(out, "doc_000", config=config, text=text, summary=summary, quick=args.quick)
    figures(result, out, args.quick)
    print(f"wrote {out}/table.md, summary.json, figures and classical_vs_tuned.gif")
    return {"cells": sw["cells"], "tuning": tu, "findings": found, "out": out}


if __name__ == "__main__":
    main(sys.argv[1:])
