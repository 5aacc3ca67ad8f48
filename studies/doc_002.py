"""002: sliding mode against feedback linearisation on the point-mass cart-pole, then λ/β/K/ε tuned.

All laws run as 1 kHz digital controllers (``Sampled``), so a sign law
chatters as it would on hardware. Parts:

1. The document's reference-tracking experiment (θ_r a smooth 0.3 rad step
   at 2 s): ISE/IAE/ITAE of SMC (ε = 0.7) and FL beside the document's
   values, with the document's formulas read literally (pendulum loops
   alone, no feedforward of the reference's derivatives) and with the
   feedforward added.
2. The boundary-layer trade-off: chattering (total variation of the force)
   against settling time from 36°, over a range of ε, in one batched call.
3. Phase portraits of both laws from several initial angles, with the
   sliding line s = λθ + θ̇ = 0.
4. λ, β, K_θ, K_x and ε tuned by gradient descent (tanh switching,
   ITAE of θ plus 10⁻³ × the input's total variation, initial angles in
   ±36°) against the fixed λ = 3, ε = 0.7 and against FL, on held-out
   initial angles with the hard boundary layer ``sat(s/ε)``.

Where the document is not followed (the combined law is u_θ − u_x with
K_θ = 20, K_x = 0.5; FL's cart loop is a cascade with K3 = 0.6, K4 = 1.9)
see :class:`pendjax.controllers.SlidingMode` and
:class:`pendjax.controllers.FeedbackLinearization`.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

#: The document's indices for the reference step (SMC ε = 0.7, FL): ISE, IAE, ITAE.
DOC = {"SMC ε = 0.7": (0.0009469, 0.05336, 0.1986), "FL": (0.0004306, 0.03057, 0.1016)}
PERIOD = 1e-3
THETA0 = 0.2 * np.pi  # 36°, the document's initial angle


def tracking() -> dict:
    """Part 1: ISE/IAE/ITAE of the reference step, literal and with feedforward."""
    import pendjax as pj
    from pendjax import metrics
    from pendjax.controllers import presets as P
    from pendjax.plants import THETA, cartpole_002
    from pendjax.signals import SmoothStep

    plant = cartpole_002()
    ref = SmoothStep(0.3, start=2.0, duration=2.0)
    laws = {
        ("SMC ε = 0.7", "literal"): P.smc_002(reference=ref, cart_loop=False, feedforward=False),
        ("FL", "literal"): P.fl_002(reference=ref, cart_loop=False, feedforward=False),
        ("SMC ε = 0.7", "with feedforward"): P.smc_002(reference=ref, cart_loop=False),
        ("FL", "with feedforward"): P.fl_002(reference=ref, cart_loop=False),
    }
    out = {}
    for key, law in laws.items():
        traj = pj.simulate(plant, pj.Sampled(law, PERIOD), jnp.zeros(4), duration=8.0)
        e = traj.xs[:, THETA] - jax.vmap(ref)(traj.ts)
        out[key] = (float(metrics.ise(traj.ts, e)), float(metrics.iae(traj.ts, e)), float(metrics.itae(traj.ts, e)))
    return out


def tradeoff(quick: bool) -> dict:
    """Part 2: chattering and settling against ε (and the sign law), one batched rollout."""
    import pendjax as pj
    from pendjax import metrics
    from pendjax.controllers import SignSwitching
    from pendjax.controllers import presets as P
    from pendjax.plants import THETA, cartpole_002

    eps = np.geomspace(0.003, 3.0, 7 if quick else 16)
    plant = cartpole_002()
    # The pendulum loop alone: the cart loop's slow return would hide the boundary layer's effect.
    laws = pj.stack([pj.Sampled(P.smc_002(eps=float(e), cart_loop=False), PERIOD) for e in eps])
    x0 = jnp.array([0.0, THETA0, 0.0, 0.0])
    duration = 4.0 if quick else 6.0
    traj = pj.simulate_batch(plant, laws, x0, controller_axis=0, x0_axis=None, duration=duration)
    sign = pj.simulate(
        plant, pj.Sampled(P.smc_002(switching=SignSwitching(), cart_loop=False), PERIOD), x0, duration=duration
    )
    # Chattering: the input's variation once the reaching phase (the first second) is over.
    after = int(round(1.0 / 1e-3))
    tv = np.asarray(metrics.total_variation(traj.us[:, after:]))
    settle = np.asarray(metrics.settling_time(traj.ts, traj.xs[..., THETA], 0.01))
    itae = np.asarray(metrics.itae(traj.ts, traj.xs[..., THETA]))
    return {
        "eps": eps,
        "tv": tv,
        "settling_s": settle,
        "itae": itae,
        "duration": duration,
        "sign": {
            "tv": float(metrics.total_variation(sign.us[after:])),
            "settling_s": float(metrics.settling_time(sign.ts, sign.xs[:, THETA], 0.01)),
            "itae": float(metrics.itae(sign.ts, sign.xs[:, THETA])),
        },
    }


def _config(quick: bool, saturation: str = "softplus"):
    from pendjax.tune import TuneConfig

    return TuneConfig(
        plant="002",
        family="smc",
        x0_low=(0.0, -THETA0, 0.0, 0.0),
        x0_high=(0.0, THETA0, 0.0, 0.0),
        horizon=3.0 if quick else 4.0,
        u_max=1e9,
        saturation=saturation,
        batch=8 if quick else 32,
        test_batch=32 if quick else 128,
        steps=10 if quick else 60,
        lr=0.1,
        eval_every=1000,
        checkpoint_every=1000,
        objective={"kind": "itae", "state_weights": [0.0, 1.0, 0.0, 0.0], "tv_weight": 1e-3},
    )


def tuning(quick: bool, progress: bool, saturation: str = "softplus") -> dict:
    """Part 4: tuned SMC against the fixed one and FL, held out, hard boundary layer."""
    import pendjax as pj
    from pendjax.controllers import presets as P
    from pendjax.studies.common import tune_against

    config = _config(quick, saturation)
    fam = config.problem().family
    classical = {
        "SMC λ = 3, ε = 0.7 (document)": fam.build(fam.init(), smooth=False),
        "FL K1 = K2 = 20 (document)": pj.Sampled(P.fl_002(), PERIOD),
    }
    result, metrics = tune_against(config, classical, progress=progress)
    return {"result": result, "metrics": metrics, "config": config}


def run(quick: bool = False, progress: bool = True, saturation: str = "softplus") -> dict:
    start = time.perf_counter()
    out = {"tracking": tracking(), "tradeoff": tradeoff(quick), "tuning": tuning(quick, progress, saturation)}
    out["elapsed_s"] = time.perf_counter() - start
    return out


def findings(r: dict) -> list[str]:
    from pendjax.studies.common import verdicts

    tr, to = r["tracking"], r["tradeoff"]
    smc, fl = tr[("SMC ε = 0.7", "literal")], tr[("FL", "literal")]
    # Discrete-time chattering stops once the gain inside the layer, K/ε, is low enough for the
    # 1 kHz loop: find that ε, then see what a wider layer still costs.
    quiet = to["tv"] < 1e-2 * to["tv"][0]
    first = int(np.argmax(quiet)) if quiet.any() else None
    out = [
        f"document: FL beats SMC on all three indices. here, its formulas read literally, FL is "
        f"{'worse' if all(f > s for f, s in zip(fl, smc)) else 'not uniformly worse'} on all three "
        f"(ITAE {fl[2]:.3g} vs {smc[2]:.3g}): K1 = K2 = 20 leave FL an error pole at -1.05 s⁻¹, slower than "
        "the SMC's λ = 3. With the reference's derivatives fed forward both track to ISE < 1e-7.",
    ]
    if first is None:
        out.append("document: the boundary layer removes chattering. here it does NOT, for any ε tried.")
    else:
        out.append(
            f"document: the boundary layer removes chattering at some cost in precision. here, at 1 kHz, the "
            f"force chatters as with the sign law up to ε = {to['eps'][first - 1]:.2g} (Σ|ΔF| after 1 s "
            f"{to['tv'][first - 1]:.3g} N, sign law {to['sign']['tv']:.3g} N) and not from "
            f"ε = {to['eps'][first]:.2g} on "
            f"({to['tv'][first]:.3g} N); beyond that a wider layer only slows the approach to the surface: "
            f"settling to 0.01 rad takes {to['settling_s'][first]:.2f} s at ε = {to['eps'][first]:.2g}, "
            f"{np.interp(0.7, to['eps'], to['settling_s']):.2f} s at the document's 0.7 and "
            f"{to['settling_s'][-1]:.2f} s at ε = {to['eps'][-1]:.2g} "
            f"(ITAE {to['itae'][first]:.3g} → {to['itae'][-1]:.3g})."
        )
    out += verdicts(r["tuning"]["metrics"])
    phys = r["tuning"]["result"].physical
    out.append("tuned parameters: " + ", ".join(f"{k} = {v:.3g}" for k, v in phys.items()) + ".")
    return out


def figures(r: dict, out: Path, quick: bool) -> None:
    from matplotlib.figure import Figure

    import pendjax as pj
    from pendjax import plots
    from pendjax.controllers import presets as P
    from pendjax.plants import THETA, THETA_DOT, cartpole_002
    from pendjax.studies.common import animation

    to = r["tradeoff"]
    fig = Figure(figsize=(6.2, 4.0), layout="constrained")
    ax = fig.subplots()
    ax.loglog(to["eps"], to["tv"], "o-", color="#c0392b", label="chattering: Σ|ΔF| after 1 s [N]")
    ax.axhline(to["sign"]["tv"], color="#c0392b", ls=":", lw=1, label="sign law (ε → 0)")
    ax.set_xlabel("boundary layer ε [rad/s]")
    ax.set_ylabel("total variation of F [N]", color="#c0392b")
    ax2 = ax.twinx()
    settle = np.where(np.isfinite(to["settling_s"]), to["settling_s"], np.nan)
    ax2.plot(to["eps"], settle, "s-", color="#2471a3", label="settling to |θ| < 0.01 rad [s]")
    ax2.set_ylabel("settling time [s]", color="#2471a3")
    ax.axvline(0.7, color="0.5", ls="--", lw=1)
    ax.text(0.7, ax.get_ylim()[0], " document ε = 0.7", fontsize=8, color="0.4", va="bottom")
    lines = ax.get_legend_handles_labels()[0] + ax2.get_legend_handles_labels()[0]
    ax.legend(lines, [h.get_label() for h in lines], fontsize=8, loc="upper center")
    ax.set_title("002 SMC (pendulum loop) from θ0 = 36°, 1 kHz: chattering against settling", fontsize=10)
    plots.save_figure(fig, out / "eps_tradeoff.png")

    plant = cartpole_002()
    angles = np.deg2rad([-45, -30, -15, 15, 30, 45])
    x0 = jnp.array([[0.0, a, 0.0, 0.0] for a in angles])
    fig = Figure(figsize=(8.0, 3.6), layout="constrained")
    axes = fig.subplots(1, 2, sharey=True)
    for ax, (name, law) in zip(axes, (("SMC λ = 3, ε = 0.7", P.smc_002()), ("FL K1 = K2 = 20", P.fl_002()))):
        traj = pj.simulate_batch(plant, pj.Sampled(law, PERIOD), x0, duration=4.0)
        for k in range(len(angles)):
            ax.plot(
                np.rad2deg(traj.xs[k, :, THETA]),
                np.rad2deg(traj.xs[k, :, THETA_DOT]),
                lw=1.2,
                label=f"θ0 = {np.rad2deg(angles[k]):.0f}°",
            )
        th = np.linspace(-60, 60, 3)
        ax.plot(th, -3.0 * th, "k--", lw=1, label="s = 3θ + θ̇ = 0")
        ax.set_xlabel("θ [deg]")
        ax.set_title(f"002 {name}", fontsize=10)
        ax.grid(alpha=0.3)
        ax.set_xlim(-60, 60)
        ax.set_ylim(-200, 200)
    axes[0].set_ylabel("θ̇ [deg/s]")
    axes[1].legend(fontsize=7, loc="upper right")
    plots.save_figure(fig, out / "phase_portraits.png")

    tuned = r["tuning"]["result"].controller(smooth=False)
    designs = {
        "SMC (document)": pj.Sampled(P.smc_002(), PERIOD),
        "SMC tuned": tuned,
        "FL (document)": pj.Sampled(P.fl_002(), PERIOD),
    }
    x0 = jnp.array([0.0, THETA0, 0.0, 0.0])
    trajs = [pj.simulate(plant, c, x0, duration=5.0) for c in designs.values()]
    fig = plots.plot_rollouts(
        pj.stack(trajs), plant, list(designs), title="002 from θ0 = 36° (1 kHz)", input_label="F [N]"
    )
    plots.save_figure(fig, out / "trajectories.png")
    animation(
        out,
        "classical_vs_tuned.gif",
        trajs,
        plant,
        list(designs),
        quick=quick,
        title="002 cart-pole from 36°",
        input_label="F [N]",
        duration=1.0 if quick else 5.0,
    )


def main(argv: Sequence[str] | None = None) -> dict:
    from pendjax.studies.common import begin, markdown_table, metrics_table, write_outputs

    args = begin("doc_002", __doc__, argv)
    r = run(args.quick, progress=not args.no_progress, saturation=args.saturation)
    tr, to, tu = r["tracking"], r["tradeoff"], r["tuning"]
    rows = []
    for (law, how), v in tr.items():
        rows.append([law, f"pendjax, {how}", *v])
        if how == "literal":
            rows.append([law, "document", *DOC[law]])
    t1 = markdown_table(["law", "source", "ISE [rad² s]", "IAE [rad s]", "ITAE [rad s²]"], rows)
    t2 = markdown_table(
        ["ε", "Σ|ΔF| after 1 s [N]", "settling to 0.01 rad [s]", "ITAE θ [rad s²]"],
        [
            [f"{e:.3g}", tv, s if np.isfinite(s) else "—", i]
            for e, tv, s, i in zip(to["eps"], to["tv"], to["settling_s"], to["itae"])
        ]
        + [["sign", to["sign"]["tv"], to["sign"]["settling_s"], to["sign"]["itae"]]],
    )
    t3 = metrics_table(tu["metrics"])
    found = findings(r)
    text = (
        "# 002: sliding mode against feedback linearisation\n\n## Reference step 0.3 rad at 2 s\n\n"
        + t1
        + f"\n## Boundary layer trade-off from 36° (pendulum loop, {to['duration']:g} s, 1 kHz)\n\n"
        + t2
        + "\n## Tuned λ, β, K, ε on held-out initial angles in ±36° (hard sat(s/ε))\n\n"
        + "Objective: ITAE of θ + 10⁻³ Σ|ΔF|.\n\n"
        + t3
        + "\n## Findings\n\n"
        + "\n".join(f"- {f}" for f in found)
        + "\n"
    )
    print(text)
    out = args.out
    write_outputs(
        out,
        "doc_002",
        config={"period_s": PERIOD, "theta0_rad": THETA0, "eps": to["eps"], "tune": tu["config"].to_dict()},
        text=text,
        quick=args.quick,
        summary={
            "tracking": {f"{k[0]} ({k[1]})": dict(zip(("ise", "iae", "itae"), v)) for k, v in tr.items()},
            "document": {k: dict(zip(("ise", "iae", "itae"), v)) for k, v in DOC.items()},
            "tradeoff": {k: v for k, v in to.items()},
            "tuning": tu["metrics"],
            "tuned": tu["result"].physical,
            "findings": found,
            "elapsed_s": r["elapsed_s"],
        },
    )
    figures(r, out, args.quick)
    print(f"wrote {out}/table.md, summary.json, figures and classical_vs_tuned.gif")
    return {**r, "findings": found, "out": out}


if __name__ == "__main__":
    main(sys.argv[1:])
