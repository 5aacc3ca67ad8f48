"""Robustness of the documents' designs: 000's push study, a 004-style table, a basin map.

* 000 (hybrid bang-bang + pole placement, 0.45 N): the largest push (a
  10 ms pulse on the cart, the document does not give its length) each pole
  set survives, by vectorised bisection, beside the document's findings
  (0.1 N fine, 1 N has a sweet spot, -10 best, nothing survives 2 N).
* 004 (reaction wheel, command limited to ±50, an assumption: the document
  gives no limit): largest initial deviation of θ_p, largest 0.1 s pulse and
  largest constant torque on the pendulum that each controller survives,
  beside the document's table (its units are not stated).
* The basin of attraction of 000's pole placement at -10 under 0.45 N.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

import jax
import numpy as np

DOC_004 = {"state feedback": ("0.9", "7", "6"), "observer (full)": ("0.6-0.7", "5", "4")}
#: The command limit assumed for 004 (the document gives none).
U_MAX_004 = 50.0


def table_004(laws: dict, quick: bool = False) -> dict:
    """004-style margins of each law on the wheel pendulum: initial deviation of θ_p, 0.1 s pulse, constant torque.

    Each margin is the largest value the closed loop recovers from, by
    vectorised bisection over 4 s rollouts.
    """
    import pendjax as pj
    from pendjax import robust

    wheel = pj.plants.reaction_wheel_004()
    it = 6 if quick else 10
    table = {}
    for name, law in laws.items():
        ic = robust.initial_margin(wheel, law, high=3.0, iterations=it, duration=4.0)
        pulse = robust.disturbance_margin(
            wheel, law, wheel.upright(), kind="pulse", high=100.0, iterations=it, width=0.1, duration=4.0
        )
        const = robust.disturbance_margin(
            wheel, law, wheel.upright(), kind="step", high=100.0, iterations=it, duration=4.0
        )
        table[name] = {
            "initial_deviation_rad": float(ic.survives[0]),
            "ic_bracketed": bool(ic.bracketed[0]),
            "pulse": float(pulse.survives[0]),
            "constant": float(const.survives[0]),
        }
    return table


def run(quick: bool = False) -> dict:
    import pendjax as pj
    from pendjax import robust
    from pendjax.controllers import presets as P

    plant = pj.plants.cartpole_000()
    poles = list(P.POLES_000)
    hybrids = pj.stack([P.hybrid_000(s) for s in poles])
    push = robust.disturbance_margin(
        plant,
        hybrids,
        plant.upright(),
        kind="pulse",
        high=4.0,
        iterations=6 if quick else 10,
        width=0.01,
        controller_axis=0,
        duration=3.0 if quick else 4.0,
    )
    sat = pj.Clip(U_MAX_004)
    laws = {
        "state feedback": P.up_controller_004().replace(saturation=sat),
        "observer (full)": P.observer_feedback_004().replace(saturation=sat),
        "observer (decoupled)": P.observer_feedback_004(decoupled=True).replace(saturation=sat),
    }
    table = table_004(laws, quick)
    res = 24 if quick else 128
    bas = robust.basin(
        plant,
        P.pole_placement_000(-10.0),
        theta_range=(-1.2, 1.2),
        theta_dot_range=(-10, 10),
        resolution=res,
        duration=3.0,
    )
    return {"poles": poles, "push": push, "table_004": table, "basin": bas}


def main(argv: Sequence[str] | None = None) -> dict:
    from pendjax import plots
    from pendjax import storage as io
    from pendjax.studies.common import markdown_table, parser

    args = parser("robustness", __doc__.splitlines()[0], saturation=False).parse_args(argv)
    jax.config.update("jax_enable_x64", True)
    r = run(args.quick)
    push = r["push"]
    rows = [
        [p, f"{s:.3f}", f"{f:.3f}", "yes" if s >= 0.1 else "no", "yes" if s >= 1 else "no", "yes" if s >= 2 else "no"]
        for p, s, f in zip(r["poles"], push.survives, push.fails)
    ]
    t1 = markdown_table(["poles at", "survives [N]", "fails at [N]", "0.1 N", "1 N", "2 N"], rows)
    best = r["poles"][int(np.argmax(push.survives))]
    n2 = int(np.sum(push.survives >= 2.0))
    findings = [
        f"document: 0.1 N is handled. here: {sum(push.survives >= 0.1)} of {len(r['poles'])} pole sets survive it "
        f"(-1 does not).",
        f"document: -10 is best overall. here the largest push is survived at {best:g}.",
        f"document: nothing survives 2 N. here {n2} pole set(s) survive a 10 ms push of 2 N"
        + (f" (by {100 * (push.survives.max() - 2) / 2:.1f} % at most)." if n2 else "."),
    ]
    rows4 = []
    for name, m in r["table_004"].items():
        doc = DOC_004.get(name, ("—", "—", "—"))
        ic = f"{m['initial_deviation_rad']:.3f}" + ("" if m["ic_bracketed"] else "+")
        rows4.append([name, ic, f"{m['pulse']:.3g}", f"{m['constant']:.3g}", *doc])
    t2 = markdown_table(
        ["controller", "max IC θ_p [rad]", "max pulse", "max constant", "doc IC", "doc pulse", "doc constant"], rows4
    )
    bas = r["basin"]
    text = (
        "# Robustness\n\n## 000 push study (hybrid, 0.45 N, 10 ms pulse)\n\n"
        + t1
        + "\n"
        + "\n".join(f"- {f}" for f in findings)
        + "\n\n## 004-style table (|u| ≤ 50)\n\n"
        + t2
        + "\n(`+`: recovered from the largest deviation tried.)\n\n## 000 basin, poles at -10, 0.45 N\n\n"
        f"{100 * bas.area_fraction:.1f}% of the grid θ ∈ [-69°, 69°], θ̇ ∈ [-10, 10] rad/s recovers "
        f"(area {bas.area:.3g} rad²/s).\n"
    )
    print(text)
    out = args.out
    io.save_text(out / "table.md", text)
    io.save_json(
        out / "summary.json",
        {
            "study": "robustness",
            "quick": args.quick,
            "push": {
                "poles": r["poles"],
                "survives_N": push.survives,
                "fails_N": push.fails,
                "bracketed": push.bracketed,
            },
            "table_004": r["table_004"],
            "findings": findings,
            "basin": {"area_fraction": bas.area_fraction, "area": bas.area},
            "metadata": io.run_metadata(),
        },
    )
    plots.save_figure(
        plots.plot_basin(bas, title="000, poles at -10, |F| ≤ 0.45 N: basin of attraction"), out / "basin_000.png"
    )
    print(f"wrote {out}/table.md, summary.json, basin_000.png")
    return {"push": push, "table_004": r["table_004"], "basin": bas, "findings": findings}


if __name__ == "__main__":
    main(sys.argv[1:])
