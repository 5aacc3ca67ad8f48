"""Shared plumbing of the study scripts: arguments, output folder, tables."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from pendjax.actuators import SATURATIONS

# The verdicts are the tuning report's own, so a study and `pendjax tune` word them alike.
from pendjax.tune.report import beats, verdicts  # noqa: F401 (re-exported for the studies)

if TYPE_CHECKING:
    from pendjax.actuators import Saturation
    from pendjax.tune import Problem, TuneConfig, TuneResult

#: The smooth actuator limits a study can tune with (``--saturation KIND``): the names of
#: :data:`pendjax.actuators.SATURATIONS` but the hard clip's. Validation always uses the hard clip.
SMOOTH_LIMITS = tuple(kind for kind, cls in SATURATIONS.items() if cls.is_smooth)


def smooth_limit(kind: str = "softplus") -> type[Saturation]:
    """The class of the smooth actuator limit named ``kind`` (one of :data:`SMOOTH_LIMITS`).

    A study turns its ``--saturation`` word into the class once, and builds
    every family's limit with it: ``smooth_limit(kind)(u_max)`` is that form
    at sharpness 20 (``SoftplusClip(u_max)`` for the default); the hard
    controller a family builds for validation is its hard clip whatever the
    form. A :class:`~pendjax.tune.TuneConfig` takes the word itself
    (``saturation=kind``).
    """
    if kind not in SMOOTH_LIMITS:
        raise ValueError(f"smooth limit must be one of {SMOOTH_LIMITS}, got {kind!r}")
    return SATURATIONS[kind]


def parser(name: str, description: str, saturation: bool = True) -> argparse.ArgumentParser:
    """The arguments every study takes; ``saturation``: also ``--saturation KIND`` (studies that tune families)."""
    p = argparse.ArgumentParser(prog=f"pendjax study run {name}", description=description)
    p.add_argument("--out", type=Path, default=Path("results") / name, help="output folder (default: results/%(prog)s)")
    p.add_argument("--quick", action="store_true", help="a small version that runs in under a minute (tests, CI)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    if saturation:
        p.add_argument(
            "--saturation",
            default="softplus",
            choices=SMOOTH_LIMITS,
            metavar="KIND",
            help="the smooth actuator limit tuning descends on, one of %(choices)s (default: %(default)s); "
            "every reported number is under the hard clip",
        )
    return p


def begin(name: str, doc: str, argv: Sequence[str] | None = None) -> argparse.Namespace:
    """Parse a study's arguments, lock its output folder and switch float64 on (every study runs in float64).

    The folder is checked (and created) before anything is computed, and
    held until the process exits (:func:`pendjax.storage.run_lock`): a
    second study writing into the same live folder is refused, not mixed
    with the first one's files.
    """
    import atexit

    import jax

    from pendjax.storage import RunFolderError, run_lock

    args = parser(name, doc.splitlines()[0]).parse_args(argv)
    try:
        atexit.register(run_lock(args.out, "--out").release)
    except RunFolderError as e:
        print(f"pendjax study run {name}: {e}", file=sys.stderr)
        raise SystemExit(2) from None
    jax.config.update("jax_enable_x64", True)
    return args


def markdown_table(headers: Sequence[str], rows: Sequence[Sequence]) -> str:
    """A GitHub-flavoured markdown table."""

    def fmt(v):
        if isinstance(v, float):
            return f"{v:.4g}"
        return str(v)

    lines = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    lines += ["| " + " | ".join(fmt(v) for v in row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------- tuned against classical


def held_out(problem: Problem, controllers: dict, smooth: dict | None = None) -> dict:
    """Held-out metrics (:func:`pendjax.tune.evaluate`) of each hard controller on ``problem``'s test set.

    ``smooth`` optionally gives the smooth counterpart per label (for the
    smooth-vs-hard gap); classical designs without one are evaluated hard twice.
    """
    from pendjax.tune import evaluate

    x_test, plants_test = problem.test_set()
    smooth = smooth or {}
    return {label: evaluate(problem, c, smooth.get(label, c), x_test, plants_test) for label, c in controllers.items()}


def tune_against(
    problem: Problem | TuneConfig, classical: dict, progress: bool = True, **tune_kw: Any
) -> tuple[TuneResult, dict]:
    """Tune ``problem`` (a Problem or a TuneConfig) and evaluate the tuned design beside the ``classical``
    hard controllers.

    Every design is evaluated on the same held-out states (and plants), with
    hard saturation, sign and switching.

    Returns
    -------
    result : TuneResult
    metrics : dict
        label -> held-out metrics; the tuned design is ``"tuned"``.
    """
    from pendjax.tune import tune

    result = tune(problem, progress=progress, **tune_kw)
    metrics = held_out(
        result.problem,
        {"tuned": result.controller(smooth=False), **classical},
        smooth={"tuned": result.controller(smooth=True)},
    )
    return result, metrics


METRIC_ROWS = (
    ("objective_hard", "held-out objective (hard)"),
    ("success_rate", "success rate"),
    ("cvar90_hard", "worst 10 % (CVaR₀.₉)"),
    ("effort", "effort ∫u² dt"),
    ("chattering_tv", "input variation Σ|Δu|"),
    ("time_saturated", "time saturated"),
)


def metrics_table(metrics: dict, rows: Sequence[tuple[str, str]] = METRIC_ROWS) -> str:
    """Designs as columns, metrics as rows (percent for rates)."""
    labels = list(metrics)
    body = []
    for key, name in rows:
        vals = [metrics[label][key] for label in labels]
        body.append(
            [name]
            + [
                f"{100 * v:.1f}%"
                if key in ("success_rate", "time_saturated")
                else (f"{v:.4g}" if v is not None and np.isfinite(v) else "—")
                for v in vals
            ]
        )
    return markdown_table(["metric"] + labels, body)


# ---------------------------------------------------------------- output


def write_outputs(out: Path, name: str, *, config: dict, text: str, summary: dict, quick: bool) -> None:
    """``table.md`` (the study's tables and findings) and ``summary.json`` with config, versions and x64 flag."""
    from pendjax import storage as io

    io.save_text(out / "table.md", text)
    io.save_json(
        out / "summary.json",
        {"study": name, "quick": quick, "config": config, **summary, "metadata": io.run_metadata()},
    )


def single(traj: Any, i: int) -> Any:
    """Rollout ``i`` of a batched trajectory."""
    import jax

    return jax.tree.map(lambda a: a[i], traj)


def animation(
    out: Path,
    filename: str,
    trajs: Sequence,
    plants: Any,
    labels: Sequence[str],
    *,
    quick: bool,
    title: str,
    input_label: str,
    duration: float | None = None,
) -> Path:
    """Side-by-side GIF of single rollouts, and each rollout saved for ``pendjax animate``."""
    from pendjax.animation import animate, save_trajectory

    plants = list(plants) if isinstance(plants, (list, tuple)) else [plants] * len(trajs)
    for traj, plant, label in zip(trajs, plants, labels):
        slug = "".join(ch if ch.isalnum() else "_" for ch in label).strip("_").lower()
        save_trajectory(out / "trajectories" / f"{Path(filename).stem}_{slug}.npz", traj, plant, label)
    # Quick runs render a few frames only: they check the pipeline, not the film.
    return animate(
        trajs,
        plants,
        labels,
        out / filename,
        fps=4 if quick else 15,
        speed=2.0 if quick else 1.0,
        duration=duration,
        title=title,
        input_label=input_label,
    )
