"""Compilation benchmark: how many programs a tuning run compiles, and whether the next run reuses them.

Counted with JAX's own compilation events (:func:`pendjax.count_compiles`),
with the persistent compilation cache off, in one process:

* the main job (``pendjax tune``'s default configuration): building its
  problem, then its tuning run (``--steps``; the number of programs does not
  depend on it), each with the programs' count and compile seconds;
* a second tuning run on a problem that differs from the first only in
  values (seed, test seed, initial-state box, actuator limit, plant mass,
  start, step count): the programs it compiles (0 is the claim);
* doc_000's four tunings (``--quick`` sizes): the three per-range pole
  tunings differ only in values and share one training program; the
  fourth, with the ordered parametrisation, is a new structure.

JSON to ``results/bench_compiles.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from pathlib import Path
from typing import Any


def _measure(fn) -> dict:
    import pendjax as pj

    t0 = time.perf_counter()
    with pj.count_compiles() as log:
        fn()
    return {
        "programs": log.n,
        "compile_s": log.seconds,
        "wall_s": time.perf_counter() - t0,
        "training_programs": sum("_train_step" in n for n in log.names),
        "evaluation_programs": sum(n.startswith("jit(_family_") or n.startswith("jit(_controller_") for n in log.names),
    }


def run(steps: int) -> dict:
    import jax

    from pendjax.studies import doc_000
    from pendjax.tune import DEFAULT_TUNE, Box, TuneConfig, tune

    rows: dict[str, Any] = {}
    holder: dict[str, Any] = {}
    config = TuneConfig.from_dict(dict(DEFAULT_TUNE, steps=steps))
    rows["main job: build the problem"] = _measure(lambda: holder.update(problem=config.problem()))
    problem = holder["problem"]
    rows[f"main job: tune ({steps} steps)"] = _measure(
        lambda: tune(problem, config.optimizer(), steps=steps, progress=False)
    )
    other = dataclasses.replace(
        problem,
        seed=11,
        test_seed=12,
        initial_states=Box([0.0, -0.4, 0.0, 0.0], [0.0, 0.2, 0.0, 0.0]),
        plant=problem.plant.replace(m=problem.plant.m * 1.1),
        family=dataclasses.replace(problem.family, limit=dataclasses.replace(problem.family.limit, u_max=0.6)),
        start=jax.tree.map(lambda a: a + 0.1, problem.start),
    )
    rows[f"second tune, other values ({steps + 3} steps)"] = _measure(
        lambda: tune(other, steps=steps + 3, progress=False)
    )
    for i, (name, (lo, hi)) in enumerate(doc_000.RANGES.items()):
        cfg = doc_000._config(lo, hi, -10.0, quick=True)
        rows[f"doc_000 tuning {i + 1}: {name}"] = _measure(lambda cfg=cfg: tune(cfg, progress=False))
    cfg = doc_000._config(*doc_000.RANGES[doc_000.WHOLE], -10.0, quick=True, ordered=True)
    rows["doc_000 tuning 4: ordered poles"] = _measure(lambda: tune(cfg, progress=False))
    return {"rows": rows, "steps": steps}


def main(argv: list | None = None) -> dict:
    os.environ["PENDJAX_COMPILATION_CACHE"] = "0"  # count compilations, not cache loads
    import jax

    from pendjax import storage as io

    p = argparse.ArgumentParser(prog="pendjax bench compiles", description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("results") / "bench_compiles.json")
    p.add_argument("--steps", type=int, default=150, help="steps of the main job's run (default 150, as the job)")
    args = p.parse_args(argv)
    jax.config.update("jax_enable_x64", True)
    jax.config.update("jax_enable_compilation_cache", False)
    res = run(args.steps)
    print(f"{'run':<48} {'programs':>8} {'training':>8} {'evaluation':>10} {'compile s':>9} {'wall s':>7}")
    for name, r in res["rows"].items():
        print(
            f"{name:<48} {r['programs']:>8} {r['training_programs']:>8} {r['evaluation_programs']:>10} "
            f"{r['compile_s']:>9.1f} {r['wall_s']:>7.1f}"
        )
    io.save_json(args.out, {"benchmark": "compiles", **res, "metadata": io.run_metadata()})
    print(f"wrote {args.out}")
    return res


if __name__ == "__main__":
    main(sys.argv[1:])
