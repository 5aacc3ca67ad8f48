"""000: pole-placement stabiliser swept over the document's poles, all cases in one batched rollout.

The document places all four poles of the 000 cart-rod at ``s`` (spread by
0.002 because MATLAB's ``place`` refuses repeats; pendjax's Ackermann
placement takes the exact repeat) for ``s`` in -1 … -20, limits the force to
0.45 N, and starts from 5° and 30°. Its findings within the linear region:
poles at -1 fail from 30°; -10 and -12 do well there (-12 best); the fastest
poles "lose some control" at 30°. Larger angles need the bang-bang swing-up
and come with the hybrid controller.
"""

from __future__ import annotations

import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

POLES = (-1.0, -5.0, -10.0, -12.0, -15.0, -18.0, -20.0)
ANGLES_DEG = (5.0, 30.0)
U_MAX = 0.45


def run(quick: bool = False) -> dict:
    """Simulate every (pole, initial angle) pair in one ``simulate_batch`` call; return the table."""
    import pendjax as pj
    from pendjax import metrics
    from pendjax.design import place
    from pendjax.plants import THETA, THETA_DOT, X, cartpole_000

    plant = cartpole_000()
    A, B = pj.linearize(plant)
    duration = 5.0 if quick else 6.0
    dt = 1e-3
    gains = [place(A, B, [s] * 4) for s in POLES]
    cases = [(s, deg) for s in POLES for deg in ANGLES_DEG]
    controllers = pj.stack([pj.StateFeedback(K=gains[POLES.index(s)], saturation=pj.Saturation(U_MAX)) for s, _ in cases])
    x0 = jnp.array([[0.0, np.deg2rad(deg), 0.0, 0.0] for _, deg in cases])
    start = time.perf_counter()
    traj = pj.simulate_batch(plant, controllers, x0, controller_axis=0, x0_axis=0, duration=duration, dt=dt)
    jax.block_until_ready(traj.xs)
    elapsed = time.perf_counter() - start

    theta = traj.xs[..., THETA]
    ts = traj.ts
    success = metrics.upright_at_end(traj.xs, THETA, THETA_DOT, angle_tol=np.deg2rad(1.0), rate_tol=0.1, window=500)
    settle = metrics.settling_time(ts, metrics.wrap_angle(theta), np.deg2rad(1.0))
    itae = metrics.itae(ts, metrics.wrap_angle(theta))
    peak_x = jnp.max(jnp.abs(traj.xs[..., X]), axis=-1)
    saturated = jnp.mean(jnp.abs(traj.us[..., 0]) >= U_MAX * (1 - 1e-9), axis=-1)
    rows = []
    for i, (s, deg) in enumerate(cases):
        ok = bool(success[i])
        rows.append({
            "pole": s, "theta0_deg": deg, "success": ok,
            "settling_s": float(settle[i]) if ok else None,
            "itae_rad_s2": float(itae[i]) if ok else None,
            "peak_cart_m": float(peak_x[i]),
            "time_saturated": float(saturated[i]),
            "K": np.asarray(gains[POLES.index(s)])[0].tolist(),
        })
    return {"rows": rows, "traj": traj, "cases": cases, "plant": plant, "duration": duration, "dt": dt,
            "elapsed_s": elapsed}


def main(argv=None) -> dict:
    from pendjax import io, plots
    from pendjax.studies.common import markdown_table, parser

    args = parser("pole_sweep_000", __doc__.splitlines()[0]).parse_args(argv)
    jax.config.update("jax_enable_x64", True)
    result = run(quick=args.quick)
    rows = result["rows"]
    out = args.out

    headers = ["poles at", "θ0", "upright", "settling [s]", "ITAE θ [rad s²]", "peak |x| [m]", "saturated"]
    table_rows = [
        [r["pole"], f"{r['theta0_deg']:.0f}°", "yes" if r["success"] else "no",
         r["settling_s"] if r["success"] else "—", r["itae_rad_s2"] if r["success"] else "—",
         r["peak_cart_m"], f"{100 * r['time_saturated']:.0f}%"]
        for r in rows
    ]
    table = markdown_table(headers, table_rows)
    findings = _findings(rows)
    text = (
        f"# 000 pole sweep, 0.45 N hard limit\n\n{len(rows)} rollouts of {result['duration']} s at "
        f"dt = {result['dt'] * 1e3:g} ms in one batched call ({result['elapsed_s']:.2f} s including compilation).\n\n"
        + table + "\n" + "\n".join(f"- {f}" for f in findings) + "\n"
    )
    print(text)
    io.save_text(out / "table.md", text)
    io.save_json(out / "summary.json", {
        "study": "pole_sweep_000", "config": {"poles": POLES, "angles_deg": ANGLES_DEG, "u_max_N": U_MAX,
                                              "duration_s": result["duration"], "dt_s": result["dt"],
                                              "quick": args.quick},
        "rows": rows, "findings": findings, "metadata": io.run_metadata(),
    })
    traj = result["traj"]
    for deg in ANGLES_DEG:
        idx = [i for i, (_, d) in enumerate(result["cases"]) if d == deg]
        sub = jax.tree.map(lambda a: a[jnp.array(idx)], traj)
        held = [r["peak_cart_m"] for i, r in enumerate(rows) if i in idx and r["success"]]
        x_span = 1.3 * max(held) if held else 1.0
        fig = plots.plot_rollouts(sub, result["plant"], [f"poles at {result['cases'][i][0]:g}" for i in idx],
                                  title=f"000 cart-rod from θ0 = {deg:g}°, |F| ≤ {U_MAX} N (falling rollouts leave the axes)",
                                  input_label="F [N]", input_limit=U_MAX,
                                  angle_range_deg=(-1.6 * deg, 1.6 * deg), second_range=(-x_span, x_span))
        plots.save_figure(fig, out / f"pole_sweep_000_{deg:g}deg.png")
    print(f"wrote {out}/table.md, summary.json and figures")
    return {"rows": rows, "findings": findings, "out": out}


def _findings(rows) -> list[str]:
    """The document's claims next to what the batch gives."""
    ok = {(r["pole"], r["theta0_deg"]): r["success"] for r in rows}
    settle = {(r["pole"], r["theta0_deg"]): r["settling_s"] for r in rows}
    at30 = [p for p in POLES if ok[(p, 30.0)]]
    best30 = min(at30, key=lambda p: settle[(p, 30.0)]) if at30 else None
    return [
        f"document: poles at -1 fail from 30°. here: {'fail' if not ok[(-1.0, 30.0)] else 'succeed'}.",
        f"document: -10 and -12 succeed from 30°. here: -10 {'succeeds' if ok[(-10.0, 30.0)] else 'fails'}, "
        f"-12 {'succeeds' if ok[(-12.0, 30.0)] else 'fails'}.",
        f"document: -12 is best at 30°. here the fastest settling from 30° is at {best30}.",
        "document: the fastest poles lose control at 30°. here, without the bang-bang swing-up, "
        + ", ".join(f"{p:g} {'holds' if ok[(p, 30.0)] else 'falls'}" for p in (-15.0, -18.0, -20.0)) + ".",
        f"from 5° every pole set {'succeeds' if all(ok[(p, 5.0)] for p in POLES) else 'except ' + ', '.join(str(p) for p in POLES if not ok[(p, 5.0)]) + ' succeeds'}.",
    ]


if __name__ == "__main__":
    main(sys.argv[1:])
