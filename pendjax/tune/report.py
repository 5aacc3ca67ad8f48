"""Tuned against classical on the held-out set, under hard limits: JSON, a markdown table, figures."""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from .. import storage as pio
from ..plants.base import describe
from .engine import TuneResult

__all__ = ["compare", "write_report", "verdicts", "beats"]

_ROWS = [
    ("objective_hard", "held-out objective (hard)"),
    ("success_rate", "success rate"),
    ("effort", "effort ∫u² dt"),
    ("chattering_tv", "chattering Σ|Δu|"),
    ("time_saturated", "time saturated"),
    ("cvar90_hard", "worst 10 % (CVaR₀.₉, hard)"),
    ("objective_smooth", "objective (smooth)"),
    ("smooth_hard_gap", "smooth − hard gap"),
]


def compare(result: TuneResult) -> dict:
    """Held-out metrics of the tuned design, its classical start and every baseline, on the same test states."""
    problem = result.problem
    x_test, plants_test = problem.test_set()
    return {
        label: {"metrics": problem.evaluate(d.hard, d.smooth, x_test, plants_test), "physical": dict(d.physical)}
        for label, d in problem.designs(result.params).items()
    }


def _table(comparison: dict) -> str:
    labels = list(comparison)
    lines = ["| metric | " + " | ".join(labels) + " |", "|---|" + "---|" * len(labels)]
    for key, name in _ROWS:
        vals = []
        for label in labels:
            v = comparison[label]["metrics"][key]
            if v is None or not np.isfinite(v):
                vals.append("—")
            else:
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
            line = (
                f"{tuned} beats {label} on the held-out hard objective by {rel:.0f} % "
                f"({t[key]:.4g} vs {c[key]:.4g}), success {100 * t['success_rate']:.0f} % vs "
                f"{100 * c['success_rate']:.0f} %"
            )
        else:
            why = []
            if not t[key] < c[key]:
                why.append(f"its objective is not lower ({t[key]:.4g} vs {c[key]:.4g})")
            if not t["success_rate"] >= c["success_rate"]:
                why.append(
                    f"it succeeds less often ({100 * t['success_rate']:.0f} % vs {100 * c['success_rate']:.0f} %)"
                )
            line = f"{tuned} does NOT beat {label}: " + " and ".join(why)
        costs = [
            f"{name} {t[k]:.3g} vs {c[k]:.3g}"
            for k, name in (("effort", "effort"), ("chattering_tv", "input variation"))
            if t[k] > 1.05 * c[k]
        ]
        out.append(line + ("; it pays with more " + ", ".join(costs) if costs else "") + ".")
    return out


def write_report(result: TuneResult, out: Path, *, input_label: str | None = None) -> dict:
    """Write ``summary.json``, ``table.md``, ``loss.png`` and ``trajectories.png``; return the comparison.

    ``input_label`` names the input with its unit in the figure (default: the plant's ``input_label``, or ``"u"``).
    """
    from .. import plots

    out = Path(out)
    problem = result.problem
    comparison = compare(result)
    verdict = verdicts({label: row["metrics"] for label, row in comparison.items()})
    table = _table(comparison)
    steps = result.history[-1]["step"] if result.history else 0
    limit = f", |u| ≤ {problem.input_limit:g}" if problem.input_limit is not None else ""
    text = (
        f"# Tuning {problem.describe()}\n\n{steps} steps, batch {problem.batch}, held-out "
        f"{problem.test_batch} states, {problem.horizon:g} s at {problem.dt * 1e3:g} ms{limit}.\n\n"
        f"{result.summary}\n\n" + table + "\n" + "\n".join(f"- {v}" for v in verdict) + "\n"
    )
    pio.save_text(out / "table.md", text)
    summary = {
        "problem": problem.describe(),
        "fingerprint": problem.fingerprint(),
        "config": result.config.to_dict() if result.config is not None else None,
        "comparison": comparison,
        "verdict": verdict,
        "n_rejected": result.n_rejected,
        "best_step": result.best_step,
        "improved": result.improved,
        "n_diverged": result.n_diverged,
        "events": result.events,
        "step_scale": result.step_scale,
        "metadata": pio.run_metadata(),
    }
    pio.save_json(out / "summary.json", summary)
    pio.save_json(out / "history.json", result.history)
    # Loss curve.
    fig = plots._figure(1, 1, (6.5, 3.6))[0]
    ax = fig.axes[0]
    steps_ = [h["step"] for h in result.history if h["loss"] is not None]
    ax.semilogy(steps_, [h["loss"] for h in result.history if h["loss"] is not None], label="training loss (smooth)")
    ev = [h for h in result.history if "test" in h]
    ax.semilogy([h["step"] for h in ev], [h["test"]["objective_hard"] for h in ev], "o-", label="held-out (hard)")
    ax.set_xlabel("step")
    ax.set_ylabel(f"{getattr(problem.objective, 'label', 'objective')} objective")
    ax.grid(True, alpha=0.3)
    ax.legend()
    pio.save_figure(fig, out / "loss.png")
    # Trajectories: the worst-case held-out state of the classical start, every design.
    designs = problem.designs(result.params)
    x_test, plants_test = problem.test_set()
    start = designs["classical (start)"]
    costs = problem.objective.per_trajectory(problem.rollouts(start.hard, x_test, plants=plants_test), False)
    worst = int(jnp.argmax(jnp.where(jnp.isfinite(costs), costs, -jnp.inf)))
    x0 = x_test[worst]
    one = (
        None
        if plants_test is None
        else jax.tree.map(lambda a: a[worst : worst + 1] if hasattr(a, "ndim") and a.ndim else a, plants_test)
    )
    trajs = [problem.rollouts(d.hard, x0[None], plants=one) for d in designs.values()]
    batch = jax.tree.map(lambda *a: jnp.concatenate(a), *trajs)
    info = describe(problem.plant)
    ia = info.angle_indices[0] if info.angle_indices else 0
    span = float(np.rad2deg(np.max(np.abs(np.asarray(x_test[:, ia]))))) * 1.8 + 5
    names = getattr(problem.plant, "state_names", None)
    start_text = ", ".join(f"{names[i] if names else i} = {np.rad2deg(float(x0[i])):.1f}°" for i in info.angle_indices)
    fig = plots.plot_rollouts(
        batch,
        problem.plant,
        list(designs),
        title=f"held-out start {start_text}"
        + (f", hard limit {problem.input_limit:g}" if problem.input_limit is not None else ""),
        input_limit=problem.input_limit,
        angle_range_deg=(-span, span),
        input_label=input_label or getattr(problem.plant, "input_label", "u"),
    )
    pio.save_figure(fig, out / "trajectories.png")
    return {"comparison": comparison, "verdict": verdict, "text": text}
