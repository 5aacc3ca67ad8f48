"""Tuned against classical on the held-out set, under hard limits: JSON, a markdown table, figures."""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from .. import io as pio
from .engine import TuneResult, _family, build_problem, evaluate

__all__ = ["compare", "write_report"]

_ROWS = [("objective_hard", "held-out objective (hard)"), ("success_rate", "success rate"),
         ("effort", "effort ∫u² dt"), ("chattering_tv", "chattering Σ|Δu|"), ("time_saturated", "time saturated"),
         ("cvar90_hard", "worst 10 % (CVaR₀.₉, hard)"), ("objective_smooth", "objective (smooth)"),
         ("smooth_hard_gap", "smooth − hard gap")]


def _designs(result: TuneResult):
    """(label, family, params) of the tuned, the initial classical and the reference design."""
    cfg = result.config
    problem = build_problem(cfg)
    designs = [("tuned", problem.family, result.params),
               ("classical (start)", problem.family, problem.family.init(**cfg.init))]
    if cfg.reference:
        fam = _family(cfg, cfg.reference["family"])
        designs.append((cfg.reference.get("label", "reference"), fam, fam.init(**cfg.reference.get("init", {}))))
    return problem, designs


def compare(result: TuneResult) -> dict:
    """Held-out metrics of every design, all on the same test states, hard and smooth."""
    problem, designs = _designs(result)
    x_test, plants_test = problem.test_set()
    return {label: {"metrics": evaluate(problem, fam.build(p, False), fam.build(p, True), x_test, plants_test),
                    "physical": fam.physical(p)} for label, fam, p in designs}


def _table(comparison: dict) -> str:
    labels = list(comparison)
    lines = ["| metric | " + " | ".join(labels) + " |", "|---|" + "---|" * len(labels)]
    for key, name in _ROWS:
        vals = []
        for label in labels:
            v = comparison[label]["metrics"][key]
            vals.append(f"{100 * v:.1f}%" if key in ("success_rate", "time_saturated") else f"{v:.4g}")
        lines.append(f"| {name} | " + " | ".join(vals) + " |")
    return "\n".join(lines) + "\n"


def _verdict(comparison: dict, ref_label: str | None) -> list[str]:
    t = comparison["tuned"]["metrics"]
    out = []
    for label in comparison:
        if label == "tuned":
            continue
        c = comparison[label]["metrics"]
        better = t["objective_hard"] < c["objective_hard"]
        no_worse = t["success_rate"] >= c["success_rate"]
        if better and no_worse:
            out.append(f"tuned beats {label}: held-out hard objective {t['objective_hard']:.4g} vs "
                       f"{c['objective_hard']:.4g}, success {100 * t['success_rate']:.1f}% vs {100 * c['success_rate']:.1f}%.")
        else:
            why = []
            if not better:
                why.append(f"its hard objective is not lower ({t['objective_hard']:.4g} vs {c['objective_hard']:.4g})")
            if not no_worse:
                why.append(f"its success rate is lower ({100 * t['success_rate']:.1f}% vs {100 * c['success_rate']:.1f}%)")
            out.append(f"tuned does NOT beat {label}: " + " and ".join(why) + ".")
        costs = [f"{name} {t[key]:.3g} vs {c[key]:.3g}" for key, name in
                 (("effort", "effort"), ("chattering_tv", "chattering")) if t[key] > c[key] * 1.001]
        if costs:
            out.append(f"it pays for it against {label} with more " + " and ".join(costs) + ".")
    return out


def write_report(result: TuneResult, out: Path) -> dict:
    """Write ``summary.json``, ``table.md``, ``loss.png`` and ``trajectories.png``; return the comparison."""
    from .. import plots

    out = Path(out)
    comparison = compare(result)
    verdict = _verdict(comparison, None)
    cfg = result.config
    table = _table(comparison)
    text = (f"# Tuning {cfg.family} on plant {cfg.plant}\n\n{cfg.steps} steps, batch {cfg.batch}, held-out "
            f"{cfg.test_batch} states, {cfg.horizon} s at {cfg.dt * 1e3:g} ms, |u| ≤ {cfg.u_max}; "
            f"{result.n_rejected} rejected steps.\n\n" + table + "\n" + "\n".join(f"- {v}" for v in verdict) + "\n")
    pio.save_text(out / "table.md", text)
    pio.save_json(out / "summary.json", {"config": cfg.to_dict(), "comparison": comparison, "verdict": verdict,
                                         "n_rejected": result.n_rejected, "metadata": pio.run_metadata()})
    pio.save_json(out / "history.json", result.history)
    # Loss curve.
    fig = plots._figure(1, 1, (6.5, 3.6))[0]
    ax = fig.axes[0]
    steps = [h["step"] for h in result.history if h["loss"] is not None]
    ax.semilogy(steps, [h["loss"] for h in result.history if h["loss"] is not None], label="training loss (smooth)")
    ev = [h for h in result.history if "test" in h]
    ax.semilogy([h["step"] for h in ev], [h["test"]["objective_hard"] for h in ev], "o-", label="held-out (hard)")
    ax.set_xlabel("step")
    ax.set_ylabel(f"{result.config.objective.get('kind', 'itae').upper()} objective")
    ax.grid(True, alpha=0.3)
    ax.legend()
    plots.save_figure(fig, out / "loss.png")
    # Trajectories: the worst-case held-out state of the classical start, every design.
    problem, designs = _designs(result)
    x_test, plants_test = problem.test_set()
    start = designs[1]
    costs = problem.objective.per_trajectory(problem.rollouts(start[1].build(start[2], False), x_test,
                                                              plants=plants_test), smooth=False)
    worst = int(jnp.argmax(jnp.where(jnp.isfinite(costs), costs, -jnp.inf)))
    x0 = x_test[worst]
    one = None if plants_test is None else jax.tree.map(lambda a: a[worst:worst + 1] if jnp.ndim(a) else a,
                                                         plants_test)
    trajs = [problem.rollouts(fam.build(p, False), x0[None], plants=one) for _, fam, p in designs]
    batch = jax.tree.map(lambda *a: jnp.concatenate(a), *trajs)
    span = float(np.rad2deg(np.max(np.abs(np.asarray(x_test[:, 1]))))) * 1.8 + 5
    fig = plots.plot_rollouts(batch, problem.plant, [d[0] for d in designs],
                              title=f"held-out start θ0 = {np.rad2deg(float(x0[1])):.1f}°, hard limit {cfg.u_max}",
                              input_limit=cfg.u_max, angle_range_deg=(-span, span),
                              input_label="F [N]" if cfg.plant in ("000", "002") else "u (motor command)")
    plots.save_figure(fig, out / "trajectories.png")
    return {"comparison": comparison, "verdict": verdict, "text": text}
