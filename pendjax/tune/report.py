"""Tuned against classical on the held-out set, under hard limits: JSON, a markdown table, figures."""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from .. import io as pio
from .engine import TuneResult, _family, build_problem, evaluate

__all__ = ["compare", "write_report", "verdicts", "beats"]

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


def beats(metrics: dict, tuned: str, other: str, key: str = "objective_hard") -> bool:
    """``tuned`` has a lower held-out hard objective than ``other`` and succeeds at least as often."""
    t, c = metrics[tuned], metrics[other]
    return t[key] < c[key] and t["success_rate"] >= c["success_rate"]


def verdicts(metrics: dict, tuned: str = "tuned", key: str = "objective_hard") -> list[str]:
    """Plain statements of where the tuned design wins and where it does not, and what it pays.

    ``metrics``: label -> held-out metrics (:func:`~pendjax.tune.evaluate`), one label being ``tuned``.
    """
    t = metrics[tuned]
    out = []
    for label, c in metrics.items():
        if label == tuned:
            continue
        if beats(metrics, tuned, label, key):
            rel = 100 * (1 - t[key] / c[key]) if c[key] else float("nan")
            line = (f"{tuned} beats {label} on the held-out hard objective by {rel:.0f} % "
                    f"({t[key]:.4g} vs {c[key]:.4g}), success {100 * t['success_rate']:.0f} % vs "
                    f"{100 * c['success_rate']:.0f} %")
        else:
            why = []
            if not t[key] < c[key]:
                why.append(f"its objective is not lower ({t[key]:.4g} vs {c[key]:.4g})")
            if not t["success_rate"] >= c["success_rate"]:
                why.append(f"it succeeds less often ({100 * t['success_rate']:.0f} % vs {100 * c['success_rate']:.0f} %)")
            line = f"{tuned} does NOT beat {label}: " + " and ".join(why)
        costs = [f"{name} {t[k]:.3g} vs {c[k]:.3g}" for k, name in (("effort", "effort"),
                                                                    ("chattering_tv", "input variation"))
                 if t[k] > 1.05 * c[k]]
        out.append(line + ("; it pays with more " + ", ".join(costs) if costs else "") + ".")
    return out


def write_report(result: TuneResult, out: Path) -> dict:
    """Write ``summary.json``, ``table.md``, ``loss.png`` and ``trajectories.png``; return the comparison."""
    from .. import plots

    out = Path(out)
    comparison = compare(result)
    verdict = verdicts({label: row["metrics"] for label, row in comparison.items()})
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
