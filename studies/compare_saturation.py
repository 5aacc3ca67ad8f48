"""The studies' tuned results with another smooth actuator limit than the families' default (softplus).

Every study that tunes a family takes ``--saturation KIND`` (:data:`pendjax.studies.common.SMOOTH_LIMITS`,
the smooth kinds of :data:`pendjax.actuators.SATURATIONS`), the smooth limit its families descend on; by
default the softplus clip. This script runs each named study once per kind, with ``--saturation KIND``,
and compares, design by design, the held-out results under the hard limits (every ``objective_hard`` /
``success_rate`` pair of a design whose name says "tuned" in the study's ``summary.json``), and the wall
time of each run::

    python -m pendjax.studies.compare_saturation --kinds softplus,polynomial --studies doc_000,lqr_plants
    python -m pendjax.studies.compare_saturation --quick        # the six default studies, small versions

Writes ``comparison.json`` and ``comparison.md`` to ``--out`` (default ``results/compare_saturation``),
and each study's own outputs under ``--out/KIND/STUDY``. Each run is a process of its own, so that
no run reuses programs another compiled and the wall times compare.
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

DEFAULT_STUDIES = ("doc_000", "doc_002", "doc_003", "doc_004", "lqr_plants", "double_pendulum")


def tuned_results(summary: Any, path: tuple = ()) -> dict:
    """``{path: (objective_hard, success_rate)}`` for every metrics dict under a key that names a tuned design."""
    found = {}
    if isinstance(summary, dict):
        if "objective_hard" in summary and any("tuned" in str(p) for p in path):
            found[" / ".join(map(str, path))] = (summary["objective_hard"], summary.get("success_rate"))
        for key, value in summary.items():
            found.update(tuned_results(value, path + (key,)))
    elif isinstance(summary, list):
        for i, value in enumerate(summary):
            found.update(tuned_results(value, path + (i,)))
    return found


def study_args(kind: str, folder: Path, quick: bool) -> list[str]:
    """The command line of one study run: its output folder and ``--saturation kind``."""
    return ["--out", str(folder), "--no-progress", "--saturation", kind] + (["--quick"] if quick else [])


def run_one(study: str, kind: str, folder: Path, quick: bool) -> None:
    """One study with ``kind`` as its families' smooth limit (``--saturation kind``), in this process."""
    module = importlib.import_module(f"pendjax.studies.{study}")
    module.main(study_args(kind, folder, quick))


def run(studies: Sequence[str], kinds: Sequence[str], out: Path, quick: bool) -> dict:
    results = {}
    for study in studies:
        for kind in kinds:
            folder = out / kind / study
            start = time.perf_counter()
            code = (
                f"from pendjax.studies.compare_saturation import run_one; from pathlib import Path; "
                f"run_one({study!r}, {kind!r}, Path({str(folder)!r}), {bool(quick)})"
            )
            subprocess.run([sys.executable, "-c", code], check=True)
            wall = time.perf_counter() - start
            summary = json.loads((folder / "summary.json").read_text())
            results.setdefault(study, {})[kind] = {"wall_s": wall, "tuned": tuned_results(summary)}
            print(f"{study} with {kind}: {wall:.0f} s, {len(results[study][kind]['tuned'])} tuned results", flush=True)
    return results


def table(results: dict, kinds: Sequence[str]) -> str:
    base, *others = kinds
    head = (
        ["study", "design / held-out set"]
        + [f"objective ({k})" for k in kinds]
        + [f"{k} ÷ {base}" for k in others]
        + [f"success ({k})" for k in kinds]
    )
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    walls = []
    for study, by_kind in results.items():
        walls.append(f"{study}: " + ", ".join(f"{k} {by_kind[k]['wall_s']:.0f} s" for k in kinds))
        for path in by_kind[base]["tuned"]:
            vals = [by_kind[k]["tuned"].get(path, (math.nan, None)) for k in kinds]
            ratios = [f"{v[0] / vals[0][0]:.3f}" if vals[0][0] else "" for v in vals[1:]]
            succ = ["" if v[1] is None else f"{100 * v[1]:.1f}%" for v in vals]
            lines.append(
                f"| {study} | {path} | "
                + " | ".join(f"{v[0]:.4g}" for v in vals)
                + " | "
                + " | ".join(ratios + succ)
                + " |"
            )
    return "\n".join(lines) + "\n\nWall time of each run: " + "; ".join(walls) + ".\n"


def main(argv: Sequence[str] | None = None) -> dict:
    p = argparse.ArgumentParser(
        prog="python -m pendjax.studies.compare_saturation", description=__doc__.splitlines()[0]
    )
    p.add_argument("--kinds", default="softplus,polynomial", help="comma-separated; the first is the reference")
    p.add_argument("--studies", default=",".join(DEFAULT_STUDIES))
    p.add_argument("--quick", action="store_true")
    p.add_argument("--out", type=Path, default=Path("results") / "compare_saturation")
    args = p.parse_args(argv)
    from pendjax.studies.common import SMOOTH_LIMITS

    kinds = [k.strip() for k in args.kinds.split(",") if k.strip()]
    bad = [k for k in kinds if k not in SMOOTH_LIMITS]
    if bad or len(kinds) < 2:
        p.error(f"--kinds: two or more of {SMOOTH_LIMITS}, got {args.kinds!r}")
    studies = [s.strip() for s in args.studies.split(",") if s.strip()]
    results = run(studies, kinds, args.out, args.quick)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "comparison.json").write_text(
        json.dumps({"kinds": kinds, "quick": args.quick, "results": results}, indent=1, default=str)
    )
    text = table(results, kinds)
    (args.out / "comparison.md").write_text(text)
    print(text)
    return results


if __name__ == "__main__":
    main(sys.argv[1:])
