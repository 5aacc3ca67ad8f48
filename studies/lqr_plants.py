"""LQR weights across the plants: tuned Q, R against hand-picked weights and the pole-placement designs.

For the 000 cart-rod (|F| ≤ 0.45 N), the 003 rig (|u| ≤ 1) and the 004
reaction wheel (|u| ≤ 50, assumed), the log-diagonal LQR weights are tuned
by gradient descent through the Riccati solution (implicit gradients,
smooth saturation) from Bryson's rule, then every design is judged on
held-out initial states under the hard limit: on the nominal plant and on
plants whose parameters are off by up to ±30 % (drawn per state; each
controller keeps its nominal model). Hand-picked weights: Q = I, R = 1 and
Bryson's rule (``Q_ii = 1/x_i,max²``, ``R = 1/u_max²``); pole placement: the
documents' designs (000 poles at -10, 004's printed K; 003 has none, its
preset stabiliser is LQR with Q = diag(1, 50, 1, 1)).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

#: Per plant: limit, initial-state box, Bryson maxima, objective weights, parameter spreads for robustness,
#: step size (004 at 0.2 overshoots into falling designs, whose gradients do not lead back).
PLANTS = {
    "000": {
        "u_max": 0.45,
        "x0_high": (0.0, np.deg2rad(30.0), 0.0, 0.0),
        "x_max": (0.5, 0.5, 1.0, 5.0),
        "weights": (1.0, 1.0, 0.0, 0.0),
        "spreads": {"m": 0.3, "l": 0.3},
        "lr": 0.2,
    },
    "003": {
        "u_max": 1.0,
        "x0_high": (0.0, np.deg2rad(20.0), 0.0, 0.0),
        "x_max": (0.5, 0.35, 1.0, 3.0),
        "weights": (1.0, 1.0, 0.0, 0.0),
        "spreads": {"m": 0.3, "l": 0.3},
        "lr": 0.2,
    },
    "004": {
        "u_max": 50.0,
        "x0_high": (0.3, 0.0, 0.0, 0.0),
        "x_max": (0.5, 300.0, 5.0, 1500.0),
        "weights": (1.0, 0.0, 0.0, 1e-4),
        "spreads": {"m": 0.3, "J_p": 0.3},
        "lr": 0.05,
    },
}


def _bryson(spec):
    return {"Q_diag": [1.0 / v**2 for v in spec["x_max"]], "R_diag": [1.0 / spec["u_max"] ** 2]}


def _config(name: str, quick: bool, spreads: dict | None = None, test_seed: int = 1, saturation: str = "softplus"):
    from pendjax.tune import TuneConfig

    spec = PLANTS[name]
    hi = spec["x0_high"]
    return TuneConfig(
        plant=name,
        family="lqr",
        init=_bryson(spec),
        x0_low=tuple(-v for v in hi),
        x0_high=hi,
        u_max=spec["u_max"],
        saturation=saturation,
        horizon=2.0 if quick else 3.0,
        batch=16 if quick else 64,
        test_batch=64 if quick else 256,
        steps=12 if quick else 80,
        lr=spec["lr"],
        eval_every=1000,
        checkpoint_every=1000,
        test_seed=test_seed,
        plant_spreads=spreads or {},
        objective={"kind": "itae", "state_weights": list(spec["weights"])},
    )


def _designs(name: str, problem) -> dict:
    """The hand-picked and pole-placement designs of one plant, hard."""
    import pendjax as pj
    from pendjax.controllers import presets as P

    fam, spec = problem.family, PLANTS[name]
    out = {
        "Q = I, R = 1": fam.build(fam.init(), smooth=False),
        "Bryson's rule (start)": fam.build(fam.init(**_bryson(spec)), smooth=False),
    }
    if name == "000":
        out["poles at -10 (document)"] = P.pole_placement_000(-10.0)
    elif name == "003":
        out["Q = diag(1, 50, 1, 1) (preset)"] = P.lqr_003(spec["u_max"])
    elif name == "004":
        out["printed K (document)"] = P.up_controller_004().replace(saturation=pj.Clip(spec["u_max"]))
    return out


def run(quick: bool = False, progress: bool = True, saturation: str = "softplus") -> dict:
    from pendjax.studies.common import held_out
    from pendjax.tune import tune

    start = time.perf_counter()
    names = ("000", "004") if quick else tuple(PLANTS)
    out = {}
    for name in names:
        config = _config(name, quick, saturation=saturation)
        result = tune(config, progress=progress)
        problem = config.problem()
        designs = {"tuned": result.controller(smooth=False), **_designs(name, problem)}
        nominal = held_out(problem, designs, smooth={"tuned": result.controller(smooth=True)})
        perturbed = held_out(
            _config(name, quick, PLANTS[name]["spreads"], test_seed=7, saturation=saturation).problem(), designs
        )
        out[name] = {"result": result, "nominal": nominal, "perturbed": perturbed, "config": config}
    return {"plants": out, "elapsed_s": time.perf_counter() - start}


def findings(r: dict) -> list[str]:
    from pendjax.studies.common import beats

    out = []
    for name, v in r["plants"].items():
        nom, per = v["nominal"], v["perturbed"]
        others = [k for k in nom if k != "tuned"]
        won = [k for k in others if beats(nom, "tuned", k)]
        lost = [k for k in others if k not in won]
        line = (
            f"{name}: on the nominal plant the tuned weights beat {len(won)} of {len(others)} fixed designs "
            f"on held-out hard ITAE" + (f" (not: {', '.join(lost)})" if lost else "") + "."
        )
        best_fixed = min(others, key=lambda k: nom[k]["objective_hard"])
        line += (
            f" Best fixed: {best_fixed}, {nom[best_fixed]['objective_hard']:.4g} against "
            f"{nom['tuned']['objective_hard']:.4g} tuned."
        )
        spreads = ", ".join(f"{k} ±{100 * s:.0f} %" for k, s in PLANTS[name]["spreads"].items())
        rob = sorted(per, key=lambda k: (-per[k]["success_rate"], per[k]["objective_hard"]))
        line += (
            f" With {spreads}: tuned succeeds on {100 * per['tuned']['success_rate']:.0f} % "
            f"(ITAE {per['tuned']['objective_hard']:.3g}); most robust: {rob[0]} "
            f"({100 * per[rob[0]]['success_rate']:.0f} %, {per[rob[0]]['objective_hard']:.3g})."
        )
        if name == "004" and lost:
            line += (
                " On 004 any diagonal Q > 0 makes LQR hold the wheel angle as well, which costs pendulum "
                "performance; the document's K leaves that pole at 0 (the doc_004 study tunes poles, which "
                "can keep it near 0, and beats the printed K)."
            )
        if rob[0] != "tuned" and per[rob[0]]["success_rate"] > per["tuned"]["success_rate"]:
            line += (
                " The nominal tuning does NOT buy robustness here: tune with plant_spreads for that "
                "(see the README's robust-tuning run)."
            )
        out.append(line)
    return out


def figures(r: dict, out: Path, quick: bool) -> None:
    from matplotlib.figure import Figure
    from matplotlib.ticker import NullFormatter

    from pendjax import plots

    plants = list(r["plants"])
    fig = Figure(figsize=(4.4 * len(plants), 4.0), layout="constrained")
    axes = fig.subplots(1, len(plants), squeeze=False)[0]
    for ax, name in zip(axes, plants):
        v = r["plants"][name]
        labels = list(v["nominal"])
        y = np.arange(len(labels))
        nom = [v["nominal"][k]["objective_hard"] for k in labels]
        per = [v["perturbed"][k]["objective_hard"] for k in labels]
        ax.barh(y - 0.2, nom, 0.4, label="nominal plant", color="#2471a3")
        ax.barh(y + 0.2, per, 0.4, label="parameters ±30 %", color="#e59866")
        for yi, k in zip(y, labels):
            s = v["perturbed"][k]["success_rate"]
            ax.text(per[labels.index(k)], yi + 0.2, f" {100 * s:.0f} % up", va="center", fontsize=7)
        ax.set_yticks(y, labels, fontsize=8)
        ax.invert_yaxis()
        ax.set_xscale("log")
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_xlabel("held-out hard ITAE (log)")
        ax.set_title(f"plant {name}, |u| ≤ {PLANTS[name]['u_max']:g}", fontsize=10)
        ax.grid(alpha=0.3, axis="x")
    handles, names = axes[0].get_legend_handles_labels()
    fig.legend(handles, names, fontsize=8, loc="outside lower center", ncol=2)
    fig.suptitle(
        "LQR weights: tuned against hand-picked and pole-placement designs (labels: success on perturbed plants)",
        fontsize=10,
    )
    plots.save_figure(fig, out / "lqr_across_plants.png")

    import jax.numpy as jnp

    import pendjax as pj
    from pendjax.studies.common import animation

    v = r["plants"]["000"]
    problem = v["config"].problem()
    designs = {"LQR tuned": v["result"].controller(smooth=False), **_designs("000", problem)}
    designs.pop("Bryson's rule (start)")
    x0 = jnp.array([0.0, np.deg2rad(28.0), 0.0, 0.0])
    trajs = [pj.simulate(problem.plant, c, x0, duration=3.0) for c in designs.values()]
    animation(
        out,
        "classical_vs_tuned.gif",
        trajs,
        problem.plant,
        list(designs),
        quick=quick,
        title="000 from 28°, |F| ≤ 0.45 N: LQR weights",
        input_label="F [N]",
        duration=1.0 if quick else 3.0,
    )


def main(argv: Sequence[str] | None = None) -> dict:
    from pendjax.studies.common import begin, markdown_table, write_outputs

    args = begin("lqr_plants", __doc__, argv)
    r = run(args.quick, progress=not args.no_progress, saturation=args.saturation)
    rows = []
    for name, v in r["plants"].items():
        for label in v["nominal"]:
            n, q = v["nominal"][label], v["perturbed"][label]
            rows.append(
                [
                    name,
                    label,
                    n["objective_hard"],
                    f"{100 * n['success_rate']:.0f}%",
                    n["effort"],
                    q["objective_hard"],
                    f"{100 * q['success_rate']:.0f}%",
                ]
            )
    table = markdown_table(
        ["plant", "design", "ITAE nominal", "success nominal", "effort nominal", "ITAE ±30 %", "success ±30 %"], rows
    )
    tuned = {name: v["result"].physical for name, v in r["plants"].items()}
    found = findings(r)
    text = (
        "# LQR weights across the plants (held out, hard limits)\n\n"
        + table
        + "\n## Tuned weights\n\n"
        + "\n".join(
            f"- {name}: Q = diag(" + ", ".join(f"{q:.3g}" for q in t["Q_diag"]) + f"), R = {t['R_diag'][0]:.3g}"
            for name, t in tuned.items()
        )
        + "\n\n## Findings\n\n"
        + "\n".join(f"- {f}" for f in found)
        + "\n"
    )
    print(text)
    out = args.out
    write_outputs(
        out,
        "lqr_plants",
        config={name: v["config"].to_dict() for name, v in r["plants"].items()},
        text=text,
        quick=args.quick,
        summary={
            "plants": {name: {"nominal": v["nominal"], "perturbed": v["perturbed"]} for name, v in r["plants"].items()},
            "tuned": tuned,
            "findings": found,
            "elapsed_s": r["elapsed_s"],
        },
    )
    figures(r, out, args.quick)
    print(f"wrote {out}/table.md, summary.json, lqr_across_plants.png and classical_vs_tuned.gif")
    return {**r, "findings": found, "out": out}


if __name__ == "__main__":
    main(sys.argv[1:])
