"""003: energy swing-up of the cart-pendulum rig, its gains k and n, the handover, and predictive control.

The motor command is limited to |u| ≤ 1. Parts:

1. Swing-up from rest hanging with the supervisor (Åström–Furuta pumping,
   coasting at E ≥ 0, LQR capture within ±20°) over a grid of the energy
   gain k and the acceleration limit n, in one batched call: time to
   capture, number of swings (sign changes of θ̇) and of input switches
   (sign changes of u) before the handover, and whether it holds.
2. k, n and the capture angle tuned by gradient descent on the smooth time
   spent outside ±20° (tanh sign, sigmoid blends, softplus limit), from
   initial states near hanging, against the fixed k = 50, n = 0.5 on
   held-out states with hard switching.
3. The hybrid handover: energy and mode against time.
4. The predictive controller's sampling-period study (the document: T0 =
   0.05 s unstable, 0.01 s stable), over T0 and the horizon N, under a push.

The document's stabiliser is a PID it does not specify; here it is the LQR
of :func:`pendjax.controllers.presets.lqr_003`.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np


def _sign_changes(v) -> int:
    v = np.asarray(v)
    v = v[v != 0]
    return int(np.sum(np.sign(v[1:]) != np.sign(v[:-1])))


def gain_grid(quick: bool) -> dict:
    """Part 1: swing-up time, swings and switches over (k, n), one batched rollout."""
    import pendjax as pj
    from pendjax import metrics
    from pendjax.controllers import presets as P
    from pendjax.plants import THETA, THETA_DOT, cartpole_003

    plant = cartpole_003()
    ks = (50.0, 100.0) if quick else (10.0, 20.0, 50.0, 100.0, 200.0)
    ns = (0.5, 1.0) if quick else (0.25, 0.5, 1.0, 2.0)
    cases = [(k, n) for k in ks for n in ns]
    laws = [P.energy_swing_up_003(k=k, n=n) for k, n in cases]
    duration, dt = (10.0, 2e-3) if quick else (20.0, 1e-3)
    traj = pj.simulate_batch(
        plant, pj.stack(laws), plant.hanging(), controller_axis=0, x0_axis=None, duration=duration, dt=dt
    )
    ok = np.asarray(
        metrics.upright_at_end(traj.xs, THETA, THETA_DOT, angle_tol=np.deg2rad(2.0), rate_tol=0.2, window=int(1.0 / dt))
    )
    rows = []
    for i, ((k, n), law) in enumerate(zip(cases, laws)):
        mode = np.asarray(jax.vmap(law.mode)(traj.xs[i]))
        captured = mode == 2
        first = int(np.argmax(captured)) if captured.any() else None
        upto = first if first is not None else len(mode)
        rows.append(
            {
                "k": k,
                "n": n,
                "swing_up_s": float(traj.ts[i, first]) if first is not None else None,
                "swings": _sign_changes(traj.xs[i, :upto, THETA_DOT]),
                "switches": _sign_changes(traj.us[i, :upto, 0]),
                "holds": bool(ok[i]),
            }
        )
    return {"rows": rows, "duration": duration, "dt": dt}


def _config(quick: bool, saturation: str = "softplus"):
    from pendjax.tune import TuneConfig

    return TuneConfig(
        plant="003",
        family="energy",
        init={"k": 50.0, "n": 0.5, "capture_angle": 0.35},
        x0_low=(0.0, np.pi - 0.1, 0.0, -0.1),
        x0_high=(0.0, np.pi + 0.1, 0.0, 0.1),
        horizon=6.0 if quick else 8.0,
        dt=4e-3 if quick else 2e-3,
        u_max=1.0,
        saturation=saturation,
        batch=4 if quick else 16,
        test_batch=16 if quick else 64,
        steps=6 if quick else 40,
        lr=0.1,
        eval_every=1000,
        checkpoint_every=1000,
        objective={"kind": "swing_up_time", "upright_angle": 0.35},
    )


def tuning(quick: bool, progress: bool, saturation: str = "softplus") -> dict:
    from pendjax.studies.common import tune_against

    config = _config(quick, saturation)
    fam = config.problem().family
    classical = {"k = 50, n = 0.5 (fixed)": fam.build(fam.init(**config.init), smooth=False)}
    result, metrics = tune_against(config, classical, progress=progress)
    return {"result": result, "metrics": metrics, "config": config}


def sampling(quick: bool) -> dict:
    """Part 4: does the predictive controller hold the pendulum through a push, over T0 and N?"""
    import pendjax as pj
    from pendjax.controllers import presets as P
    from pendjax.plants import THETA, cartpole_003

    plant = cartpole_003()
    push = pj.Pulse(0.5, 0.5, 0.1)
    periods = (0.01, 0.05) if quick else (0.01, 0.02, 0.05)
    horizons = (10, 50) if quick else (10, 20, 50)
    # Quick runs skip the one cell the claims do not need (each cell compiles its own controller).
    cells = [(T0, N) for T0 in periods for N in horizons if not (quick and (T0, N) == (0.05, 50))]
    out = {}
    for T0, N in cells:
        traj = pj.simulate(
            plant,
            P.predictive_003(period=T0, horizon=N, lam=0.1),
            jnp.array([0, 0.05, 0, 0.0]),
            duration=3.0,
            disturbance=push,
        )
        peak = float(jnp.max(jnp.abs(traj.xs[:, THETA]))) if bool(traj.is_finite()) else float("inf")
        out[(T0, N)] = {"holds": bool(np.isfinite(peak) and peak < 0.2), "peak_theta_rad": peak}
    return {"cells": out, "periods": periods, "horizons": horizons}


def run(quick: bool = False, progress: bool = True, saturation: str = "softplus") -> dict:
    start = time.perf_counter()
    r = {"grid": gain_grid(quick), "tuning": tuning(quick, progress, saturation), "sampling": sampling(quick)}
    r["elapsed_s"] = time.perf_counter() - start
    return r


def findings(r: dict) -> list[str]:
    from pendjax.studies.common import verdicts

    rows = r["grid"]["rows"]
    held = [row for row in rows if row["holds"]]
    out = [
        f"{len(held)} of {len(rows)} (k, n) pairs swing the pendulum up from rest hanging and hold it "
        f"within {r['grid']['duration']:g} s."
    ]
    if held:
        fast = min(held, key=lambda row: row["swing_up_s"])
        out.append(
            f"fastest: k = {fast['k']:g}, n = {fast['n']:g} captures at {fast['swing_up_s']:.2f} s after "
            f"{fast['swings']} swings; larger n (more acceleration allowed) swings up in fewer swings, as the "
            "document describes."
            if _fewer_swings_with_n(rows)
            else f"fastest: k = {fast['k']:g}, n = {fast['n']:g} at {fast['swing_up_s']:.2f} s; the number of "
            "swings does NOT fall monotonically with n here."
        )
    tuned = r["tuning"]["metrics"]
    out += verdicts(tuned)
    phys = r["tuning"]["result"].physical
    out.append(
        "tuned: "
        + ", ".join(f"{k} = {v:.3g}" for k, v in phys.items())
        + " (objective: mean time outside ±20°, hard switching on held-out states)."
    )
    if phys["capture_angle_deg"] > 30.0:
        out.append(
            f"the tuned capture angle, {phys['capture_angle_deg']:.0f}°, hands over far from upright: the "
            "saturated LQR catches the pendulum from there in this model. That gain rests on the model "
            "being right about the rig; the classical 20° leaves more margin."
        )
    cells = r["sampling"]["cells"]
    out.append(
        "document: T0 = 0.05 s unstable, 0.01 s stable. here, under a 0.5 N·0.1 s push, "
        + "; ".join(
            f"T0 = {T0:g} s, N = {N}: {'holds' if c['holds'] else 'falls'} (N·T0 = {N * T0:g} s)"
            for (T0, N), c in cells.items()
        )
        + ". What decides is the horizon in time N·T0 against the pendulum's 0.18 s unstable time "
        "constant, not T0 alone (the document does not give N)."
    )
    return out


def _fewer_swings_with_n(rows) -> bool:
    by_k = {}
    for row in rows:
        if row["holds"]:
            by_k.setdefault(row["k"], []).append((row["n"], row["swings"]))
    return all(all(b[1] <= a[1] for a, b in zip(v, v[1:])) for v in by_k.values() if len(v) > 1)


def figures(r: dict, out: Path, quick: bool) -> None:
    from matplotlib.figure import Figure

    import pendjax as pj
    from pendjax import plots
    from pendjax.controllers import presets as P
    from pendjax.plants import THETA, cartpole_003
    from pendjax.studies.common import animation

    rows = r["grid"]["rows"]
    ks = sorted({row["k"] for row in rows})
    ns = sorted({row["n"] for row in rows})
    grid = np.full((len(ns), len(ks)), np.nan)
    for row in rows:
        if row["holds"] and row["swing_up_s"] is not None:
            grid[ns.index(row["n"]), ks.index(row["k"])] = row["swing_up_s"]
    fig = Figure(figsize=(5.6, 3.8), layout="constrained")
    ax = fig.subplots()
    im = ax.imshow(grid, origin="lower", cmap="viridis_r", aspect="auto")
    mid = np.nanmean([np.nanmin(grid), np.nanmax(grid)]) if np.isfinite(grid).any() else 0.0
    for row in rows:
        i, j = ns.index(row["n"]), ks.index(row["k"])
        held = row["holds"] and row["swing_up_s"] is not None
        text = f"{row['swing_up_s']:.1f} s\n{row['swings']} sw" if held else "fails"
        # Dark text on the light (fast) end of the colour map, light text on the dark end.
        ax.text(
            j, i, text, ha="center", va="center", fontsize=7, color="w" if held and row["swing_up_s"] > mid else "k"
        )
    ax.set_xticks(range(len(ks)), [f"{k:g}" for k in ks])
    ax.set_yticks(range(len(ns)), [f"{n:g}" for n in ns])
    ax.set_xlabel("energy gain k")
    ax.set_ylabel("acceleration limit n [g]")
    fig.colorbar(im, ax=ax, label="time to capture [s]")
    ax.set_title("003 swing-up from rest hanging, |u| ≤ 1 (sw = swings)", fontsize=10)
    plots.save_figure(fig, out / "gain_grid.png")

    plant = cartpole_003()
    tuned = r["tuning"]["result"].controller(smooth=False)
    classical = P.energy_swing_up_003()
    x0 = plant.hanging().at[THETA].add(0.05)
    duration = 6.0 if quick else 10.0
    trajs = {
        "k = 50, n = 0.5 (fixed)": (classical, pj.simulate(plant, classical, x0, duration=duration)),
        "tuned": (tuned, pj.simulate(plant, tuned, x0, duration=duration)),
    }
    fig = Figure(figsize=(8.0, 5.2), layout="constrained")
    axes = fig.subplots(3, 1, sharex=True)
    scale = 2 * plant.m * plant.g * plant.l
    for name, (law, traj) in trajs.items():
        E = np.asarray(jax.vmap(plant.pendulum_energy)(traj.xs)) / scale
        mode = np.asarray(jax.vmap(law.mode)(traj.xs))
        axes[0].plot(traj.ts, np.rad2deg(np.asarray(traj.xs[:, THETA])), label=name, lw=1.2)
        axes[1].plot(traj.ts, E, lw=1.2)
        axes[2].step(traj.ts, mode, where="post", lw=1.2)
    axes[0].set_ylabel("θ [deg] (upright: 0, 360)")
    axes[0].set_yticks([0, 90, 180, 270, 360])
    axes[0].legend(fontsize=8)
    axes[1].set_ylabel("E / 2mgl")
    axes[1].axhline(0.0, color="0.5", lw=0.8, ls="--")
    axes[2].set_yticks([0, 1, 2], ["pump", "coast", "LQR"])
    axes[2].set_xlabel("t [s]")
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.suptitle("003 handover: energy pumping, coasting, capture by the stabiliser", fontsize=10)
    plots.save_figure(fig, out / "handover.png")
    labels = list(trajs)
    animation(
        out,
        "classical_vs_tuned.gif",
        [t for _, t in trajs.values()],
        plant,
        labels,
        quick=quick,
        title="003 swing-up from hanging, |u| ≤ 1",
        input_label="u",
        duration=1.0 if quick else duration,
    )


def main(argv: Sequence[str] | None = None) -> dict:
    from pendjax.studies.common import begin, markdown_table, metrics_table, write_outputs

    args = begin("doc_003", __doc__, argv)
    r = run(args.quick, progress=not args.no_progress, saturation=args.saturation)
    g, tu, sa = r["grid"], r["tuning"], r["sampling"]
    t1 = markdown_table(
        ["k", "n [g]", "capture at [s]", "swings", "switches", "holds"],
        [
            [
                row["k"],
                row["n"],
                row["swing_up_s"] if row["swing_up_s"] is not None else "—",
                row["swings"],
                row["switches"],
                "yes" if row["holds"] else "no",
            ]
            for row in g["rows"]
        ],
    )
    t2 = metrics_table(tu["metrics"])
    t3 = markdown_table(
        ["T0 [s]"] + [f"N = {N}" for N in sa["horizons"]],
        [
            [T0]
            + [
                ("—" if (T0, N) not in sa["cells"] else "holds" if sa["cells"][(T0, N)]["holds"] else "falls")
                for N in sa["horizons"]
            ]
            for T0 in sa["periods"]
        ],
    )
    found = findings(r)
    text = (
        "# 003: energy swing-up and predictive control, |u| ≤ 1\n\n"
        f"## Swing-up from rest hanging over k and n ({g['duration']:g} s at dt = {g['dt'] * 1e3:g} ms)\n\n"
        + t1
        + "\n## Tuned k, n and capture angle (held out, hard switching)\n\nObjective: time outside ±20°.\n\n"
        + t2
        + "\n## Predictive control: sampling period T0 and horizon N, 0.5 N push for 0.1 s\n\n"
        + t3
        + "\n## Findings\n\n"
        + "\n".join(f"- {f}" for f in found)
        + "\n"
    )
    print(text)
    out = args.out
    write_outputs(
        out,
        "doc_003",
        config={
            "grid": {"duration_s": g["duration"], "dt_s": g["dt"]},
            "tune": tu["config"].to_dict(),
            "sampling": {"periods_s": sa["periods"], "horizons": sa["horizons"]},
        },
        text=text,
        quick=args.quick,
        summary={
            "grid": g["rows"],
            "tuning": tu["metrics"],
            "tuned": tu["result"].physical,
            "sampling": [{"T0": k[0], "N": k[1], **v} for k, v in sa["cells"].items()],
            "findings": found,
            "elapsed_s": r["elapsed_s"],
        },
    )
    figures(r, out, args.quick)
    print(f"wrote {out}/table.md, summary.json, figures and classical_vs_tuned.gif")
    return {**r, "findings": found, "out": out}


if __name__ == "__main__":
    main(sys.argv[1:])
