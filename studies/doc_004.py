"""004: the reaction-wheel pendulum, its gains, observers, up/down switching and swing-up, then tuned poles.

Parts:

1. K from the document's poles (-3.9 ± 8.65j, -3.9, 0) by pendjax's
   placement, with the text's a = 8.3² and with a = 69.94 (which its
   printed gains imply), beside the printed up and down gains.
2. Observers from y = (θ_p, θ_r): the full 4-state design and the
   decoupled one, from a wrong initial estimate, without and with the
   bearing friction the design ignores.
3. Up/down switching and the swing-up by the unstable down controller.
4. The 004-style robustness table (|u| ≤ 50 assumed: the document gives
   no limit) for the document's designs and the tuned one.
5. The four closed-loop poles tuned by gradient descent (ITAE of θ_p with
   a small weight on the wheel speed, θ_p0 within ±0.5 rad, softplus
   limit) against the document's K, on held-out states under the hard limit.
   Tuned poles are all stable, so the tuned loop also holds the wheel
   angle, which the document's pole at 0 leaves free.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from pathlib import Path

import jax.numpy as jnp
import numpy as np

U_MAX = 50.0
TWO_PAIRS = "tuned from two pairs"
A_PRINTED = 69.938


def gains() -> dict:
    """Part 1: our K (document order θ_p, θ̇_p, θ_r, θ̇_r) against the printed ones."""
    import pendjax as pj
    from pendjax.controllers import presets as P
    from pendjax.design import place
    from pendjax.plants import FRAME_004, reaction_wheel_004

    out = {}
    for a, label in ((8.3**2, "a = 8.3² (text)"), (A_PRINTED, "a = 69.94 (implied)")):
        plant = reaction_wheel_004(a=a, viscous=0.0, coulomb=0.0)
        up = FRAME_004.gain_to_doc(place(*pj.linearize(plant), np.array(P.POLES_004)))[0]
        down = FRAME_004.gain_to_doc(place(*pj.linearize(plant, x_eq=plant.hanging()), np.array(P.POLES_004)))[0]
        out[label] = {"up": np.asarray(up).tolist(), "down": np.asarray(down).tolist()}
    out["document"] = {"up": list(P.K_UP_004), "down": list(P.K_DOWN_004)}
    return out


def observers() -> dict:
    """Part 2: estimation from a wrong estimate, both designs, with and without friction."""
    import pendjax as pj
    from pendjax import metrics
    from pendjax.controllers import presets as P
    from pendjax.plants import THETA_P, THETA_P_DOT, THETA_R_DOT, reaction_wheel_004

    x0 = jnp.array([0.1, 0.0, 0.0, 0.0])
    x_hat0 = jnp.array([0.05, 0.0, 0.0, 0.0])
    out = {}
    for friction in (False, True):
        wheel = reaction_wheel_004() if friction else reaction_wheel_004(viscous=0.0, coulomb=0.0)
        for decoupled in (False, True):
            law = P.observer_feedback_004(decoupled=decoupled, x_hat0=x_hat0)
            traj = pj.simulate(wheel, law, x0, duration=10.0)
            ok = bool(
                metrics.upright_at_end(
                    traj.xs, THETA_P, THETA_P_DOT, angle_tol=np.deg2rad(1.0), rate_tol=0.1, window=1000
                )
            )
            out[("decoupled" if decoupled else "full", "with friction" if friction else "no friction")] = {
                "traj": traj,
                "holds": ok,
                "final_wheel_speed": float(traj.final_state[THETA_R_DOT]),
            }
    return out


def switching() -> dict:
    """Part 3: from hanging, the stable down controller settles, the swing-up one swings up and holds."""
    import pendjax as pj
    from pendjax import metrics
    from pendjax.controllers import presets as P
    from pendjax.plants import THETA_P, THETA_P_DOT, reaction_wheel_004

    wheel = reaction_wheel_004()
    x0 = wheel.hanging().at[THETA_P].add(-0.05)
    laws = {"up/down switching": P.switching_004(), "swing-up (unstable down K)": P.swing_up_004()}
    out = {}
    for name, law in laws.items():
        traj = pj.simulate(wheel, law, x0, duration=10.0)
        up = bool(
            metrics.upright_at_end(traj.xs, THETA_P, THETA_P_DOT, angle_tol=np.deg2rad(1.0), rate_tol=0.1, window=1000)
        )
        hanging = float(jnp.abs(metrics.wrap_angle(traj.final_state[THETA_P] - jnp.pi))) < 0.01
        out[name] = {"traj": traj, "upright": up, "hanging": hanging}
    return out


def _config(quick: bool, two_pairs: bool = False, saturation: str = "softplus"):
    from pendjax.tune import TuneConfig

    # The document's poles (its 0 as -0.05); or, with two_pairs, the two real poles as a second pair.
    init = (
        {"poles": [], "pairs": [[-3.9, 8.65], [-2.0, 1.0]]}
        if two_pairs
        else {"poles": [-3.9, -0.05], "pairs": [[-3.9, 8.65]]}
    )
    return TuneConfig(
        plant="004",
        family="poles",
        init=init,
        x0_low=(-0.5, 0.0, 0.0, 0.0),
        x0_high=(0.5, 0.0, 0.0, 0.0),
        u_max=U_MAX,
        saturation=saturation,
        horizon=2.0 if quick else 3.0,
        batch=16 if quick else 64,
        test_batch=64 if quick else 256,
        steps=12 if quick else 60,
        lr=0.1,
        eval_every=1000,
        checkpoint_every=1000,
        objective={"kind": "itae", "state_weights": [1.0, 0.0, 0.0, 1e-4]},
    )


def tuning(quick: bool, progress: bool, saturation: str = "softplus") -> dict:
    import pendjax as pj
    from pendjax.controllers import presets as P
    from pendjax.studies.common import tune_against

    config = _config(quick, saturation=saturation)
    classical = {"document K": P.up_controller_004().replace(saturation=pj.Clip(U_MAX))}
    result, metrics = tune_against(config, classical, progress=progress)
    # Another start: all four poles as two complex pairs (more freedom for the wheel's modes).
    from pendjax.tune import tune

    pairs = tune(_config(quick, two_pairs=True, saturation=saturation), progress=progress)
    metrics[TWO_PAIRS] = result.problem.evaluate(pairs.controller(False), pairs.controller(True))
    return {"result": result, "metrics": metrics, "config": config, "two_pairs": pairs}


def run(quick: bool = False, progress: bool = True, saturation: str = "softplus") -> dict:
    import pendjax as pj
    from pendjax.controllers import presets as P
    from pendjax.studies.robustness import table_004

    start = time.perf_counter()
    r = {
        "gains": gains(),
        "observers": observers(),
        "switching": switching(),
        "tuning": tuning(quick, progress, saturation),
    }
    sat = pj.Clip(U_MAX)
    laws = {
        "document K": P.up_controller_004().replace(saturation=sat),
        "observer (full)": P.observer_feedback_004().replace(saturation=sat),
        "observer (decoupled)": P.observer_feedback_004(decoupled=True).replace(saturation=sat),
        "tuned poles": r["tuning"]["result"].controller(smooth=False),
    }
    r["robustness"] = table_004(laws, quick)
    r["elapsed_s"] = time.perf_counter() - start
    return r


def findings(r: dict) -> list[str]:
    from pendjax.studies.common import verdicts

    g = r["gains"]
    doc, ours, text = (np.array(g[k]["up"]) for k in ("document", "a = 69.94 (implied)", "a = 8.3² (text)"))
    idx = [0, 1, 3]
    rel = lambda a, b: float(np.max(np.abs(a[idx] - b[idx]) / np.abs(b[idx])))  # noqa: E731
    ob = r["observers"]
    sw = r["switching"]
    rob = r["robustness"]
    out = [
        f"document K from its poles: with a = 69.94 pendjax's placement matches the printed gains to "
        f"{100 * rel(ours, doc):.2g} % (down gains "
        f"{100 * rel(np.array(g['a = 69.94 (implied)']['down']), np.array(g['document']['down'])):.2g} %); "
        f"with the text's a = 8.3² they differ by up to {100 * rel(text, doc):.2g} %, so the printed K implies "
        "ω = 8.363 rad/s, which the text rounds to 8.3.",
        "observers without friction: full "
        + ("holds" if ob[("full", "no friction")]["holds"] else "falls")
        + ", decoupled "
        + ("holds" if ob[("decoupled", "no friction")]["holds"] else "falls")
        + "; with the bearing friction the decoupled observers "
        + ("still hold" if ob[("decoupled", "with friction")]["holds"] else "fail")
        + f" (wheel at {ob[('decoupled', 'with friction')]['final_wheel_speed']:.3g} rad/s after 10 s) while the full "
        f"design's larger cross gains let the wheel run to "
        f"{ob[('full', 'with friction')]['final_wheel_speed']:.3g} rad/s "
        "(the document, too, found its observer less effective on the rig).",
        "from hanging: up/down switching "
        + ("settles hanging" if sw["up/down switching"]["hanging"] else "does not settle")
        + ", and the swing-up by the unstable down controller "
        + ("swings up and holds" if sw["swing-up (unstable down K)"]["upright"] else "does NOT swing up")
        + ".",
        f"robustness (|u| ≤ {U_MAX:g} assumed; margins are the recovering interval from 0): the document's K "
        f"recovers from θ_p up to {rob['document K']['initial_deviation_rad']:.3f} rad (document 0.9), the full "
        f"observer from {rob['observer (full)']['initial_deviation_rad']:.3f} rad (document 0.6-0.7), the decoupled "
        f"one from {rob['observer (decoupled)']['initial_deviation_rad']:.3f} rad. The document does not state the "
        "units of its disturbance columns.",
        "tuned poles against the document's K on the margins: "
        + "; ".join(
            f"{label} {rob['tuned poles'][key]:.3g} vs {rob['document K'][key]:.3g} "
            f"({'wider' if rob['tuned poles'][key] > rob['document K'][key] else 'NOT wider'})"
            for key, label in (
                ("initial_deviation_rad", "initial θ_p"),
                ("pulse", "0.1 s pulse"),
                ("constant", "constant torque"),
            )
        )
        + ". The tuning optimised ITAE from ±0.5 rad, not the margins.",
    ]
    out += verdicts({k: v for k, v in r["tuning"]["metrics"].items() if k != TWO_PAIRS})
    poles = r["tuning"]["result"].physical["poles"]
    out.append("tuned poles: " + ", ".join(f"{complex(p):.3g}" for p in poles) + ".")
    m = r["tuning"]["metrics"]
    a, b = m[TWO_PAIRS]["objective_hard"], m["tuned"]["objective_hard"]
    out.append(
        "started from two complex pairs instead (-3.9 ± 8.65j, -2 ± 1j), the tuning ends at "
        + ", ".join(f"{complex(p):.3g}" for p in r["tuning"]["two_pairs"].physical["poles"])
        + f" with held-out ITAE {a:.4g} against {b:.4g} from the document's start "
        + f"({100 * abs(1 - a / b):.0f} % {'lower' if a < b else 'higher'}), success "
        + f"{100 * m[TWO_PAIRS]['success_rate']:.0f} %."
    )
    return out


def figures(r: dict, out: Path, quick: bool) -> None:
    from matplotlib.figure import Figure

    import pendjax as pj
    from pendjax import plots
    from pendjax.controllers import presets as P
    from pendjax.plants import THETA_P, THETA_R_DOT, reaction_wheel_004
    from pendjax.studies.common import animation

    fig = Figure(figsize=(8.0, 3.4), layout="constrained")
    axes = fig.subplots(1, 2)
    for (design, friction), v in r["observers"].items():
        traj = v["traj"]
        ls = "-" if design == "decoupled" else "--"
        axes[0].plot(traj.ts, np.rad2deg(np.asarray(traj.xs[:, THETA_P])), ls=ls, lw=1.2, label=f"{design}, {friction}")
        axes[1].plot(traj.ts, np.asarray(traj.xs[:, THETA_R_DOT]), ls=ls, lw=1.2)
    axes[0].set_ylabel("θ_p [deg]")
    axes[0].set_ylim(-8, 8)
    axes[1].set_ylabel("wheel speed θ̇_r [rad/s]")
    axes[1].set_yscale("symlog", linthresh=10.0)
    for ax in axes:
        ax.set_xlabel("t [s]")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle("004 observer feedback from y = (θ_p, θ_r), estimate off by 0.05 rad", fontsize=10)
    plots.save_figure(fig, out / "observers.png")

    wheel = reaction_wheel_004()
    fig = Figure(figsize=(8.0, 3.2), layout="constrained")
    ax = fig.subplots()
    for name, v in r["switching"].items():
        ax.plot(v["traj"].ts, np.rad2deg(np.asarray(v["traj"].xs[:, THETA_P])), lw=1.2, label=name)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("θ_p [deg] (0 = upright)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("004 from hanging: switching settles down, the unstable down controller swings up", fontsize=10)
    plots.save_figure(fig, out / "swing_up.png")

    tuned = r["tuning"]["result"].controller(smooth=False)
    doc = P.up_controller_004().replace(saturation=pj.Clip(U_MAX))
    x0 = jnp.array([0.45, 0.0, 0.0, 0.0])
    trajs = [pj.simulate(wheel, c, x0, duration=3.0) for c in (doc, tuned)]
    fig = plots.plot_rollouts(
        pj.stack(trajs),
        wheel,
        ["document K", "tuned poles"],
        second_state=3,
        title=f"004 from θ_p = 0.45 rad, |u| ≤ {U_MAX:g}",
        input_label="u",
        input_limit=U_MAX,
    )
    plots.save_figure(fig, out / "tuned_vs_document.png")
    swing = r["switching"]["swing-up (unstable down K)"]["traj"]
    animation(
        out,
        "classical_vs_tuned.gif",
        trajs + [swing],
        wheel,
        ["document K from 0.45 rad", "tuned poles from 0.45 rad", "swing-up from hanging"],
        quick=quick,
        title="004 reaction-wheel pendulum",
        input_label="u",
        duration=1.0 if quick else 3.0,
    )


def main(argv: Sequence[str] | None = None) -> dict:
    from pendjax.studies.common import begin, markdown_table, metrics_table, write_outputs
    from pendjax.studies.robustness import DOC_004

    args = begin("doc_004", __doc__, argv)
    r = run(args.quick, progress=not args.no_progress, saturation=args.saturation)
    g = r["gains"]
    t1 = markdown_table(
        ["source", "K_up (θ_p, θ̇_p, θ_r, θ̇_r)", "K_down"],
        [
            [k, ", ".join(f"{v:.4g}" for v in g[k]["up"]), ", ".join(f"{v:.4g}" for v in g[k]["down"])]
            for k in ("document", "a = 69.94 (implied)", "a = 8.3² (text)")
        ],
    )
    t2 = markdown_table(
        ["observer", "bearing friction", "holds θ_p", "wheel speed at 10 s [rad/s]"],
        [[k[0], k[1], "yes" if v["holds"] else "no", v["final_wheel_speed"]] for k, v in r["observers"].items()],
    )
    rows = []
    for name, m in r["robustness"].items():
        doc = DOC_004.get(name.replace("document K", "state feedback"), ("—", "—", "—"))
        ic = f"{m['initial_deviation_rad']:.3f}" + ("" if m["ic_bracketed"] else "+")
        rows.append([name, ic, f"{m['pulse']:.3g}", f"{m['constant']:.3g}", *doc])
    t3 = markdown_table(
        ["controller", "max θ_p0 [rad]", "max 0.1 s pulse", "max constant", "doc θ_p0", "doc pulse", "doc constant"],
        rows,
    )
    t4 = metrics_table(r["tuning"]["metrics"])
    found = findings(r)
    text = (
        "# 004: reaction-wheel pendulum\n\n## Gains from the document's poles\n\n"
        + t1
        + "\n## Observers (estimate off by 0.05 rad)\n\n"
        + t2
        + f"\n## Robustness (|u| ≤ {U_MAX:g}; `+`: recovered from the largest deviation tried)\n\n"
        + t3
        + "\n## Tuned poles against the document's K (held out, hard limit)\n\n"
        + "Objective: ITAE of √(θ_p² + 10⁻⁴ θ̇_r²), θ_p0 uniform in ±0.5 rad.\n\n"
        + t4
        + "\n## Findings\n\n"
        + "\n".join(f"- {f}" for f in found)
        + "\n"
    )
    print(text)
    out = args.out
    write_outputs(
        out,
        "doc_004",
        config={"u_max": U_MAX, "tune": r["tuning"]["config"].to_dict()},
        text=text,
        quick=args.quick,
        summary={
            "gains": g,
            "observers": {
                f"{k[0]}, {k[1]}": {kk: vv for kk, vv in v.items() if kk != "traj"} for k, v in r["observers"].items()
            },
            "switching": {k: {kk: vv for kk, vv in v.items() if kk != "traj"} for k, v in r["switching"].items()},
            "robustness": r["robustness"],
            "tuning": r["tuning"]["metrics"],
            "tuned": r["tuning"]["result"].physical,
            "tuned_two_pairs": r["tuning"]["two_pairs"].physical,
            "findings": found,
            "elapsed_s": r["elapsed_s"],
        },
    )
    figures(r, out, args.quick)
    print(f"wrote {out}/table.md, summary.json, figures and classical_vs_tuned.gif")
    return {**r, "findings": found, "out": out}


if __name__ == "__main__":
    main(sys.argv[1:])
