"""Tuning benchmark: the optimiser step of an LQR-weight tuning over a large batch.

The 000 LQR study of ``pendjax tune`` at batch 1024, 2 s at 1 ms: compile
time of one step (loss, gradient through 1024 rollouts and the Riccati
solve), the median time of a step, the implied time of a 300-step run, and
XLA's temporary memory of the step with and without ``jax.checkpoint`` on the
rollout. ``--steps`` steps are timed (the 300-step figure is that median ×
300, labelled as such). JSON to ``results/bench_tune.json``.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import jax
import numpy as np


def run(batch: int, steps: int, horizon: float) -> dict:
    import optax

    from pendjax.tune import DEFAULT_TUNE, TuneConfig

    cfg = TuneConfig.from_dict(dict(DEFAULT_TUNE, batch=batch, horizon=horizon))
    problem = cfg.problem()
    params = problem.family.init(**cfg.init)
    opt = optax.chain(optax.clip_by_global_norm(cfg.clip_norm), optax.adam(cfg.lr))
    rows = {}
    for ckpt in (True, False):

        def loss(p, x0):
            ctrl = problem.family.build(p, smooth=True)
            return problem.objective(problem.rollouts(ctrl, x0, checkpoint=ckpt), smooth=True)

        @jax.jit
        def step(p, s, k):
            x0 = problem.sample_x0(jax.random.fold_in(jax.random.PRNGKey(0), k), batch)
            value, grads = jax.value_and_grad(loss)(p, x0)
            updates, s = opt.update(grads, s, p)
            return optax.apply_updates(p, updates), s, value

        state = opt.init(params)
        t0 = time.perf_counter()
        compiled = step.lower(params, state, 0).compile()
        compile_s = time.perf_counter() - t0
        mem = compiled.memory_analysis()
        p, s = params, state
        p, s, v = compiled(p, s, 0)
        jax.block_until_ready(v)
        times = []
        for k in range(1, steps + 1):
            t = time.perf_counter()
            p, s, v = compiled(p, s, k)
            jax.block_until_ready(v)
            times.append(time.perf_counter() - t)
        med = float(np.median(times))
        rows["checkpoint" if ckpt else "no_checkpoint"] = {
            "compile_s": compile_s,
            "step_s_median": med,
            "steps_per_s": 1.0 / med,
            "implied_300_steps_s": 300 * med,
            "temp_bytes": int(mem.temp_size_in_bytes) if mem else None,
            "timed_steps": steps,
        }
    return {"batch": batch, "horizon_s": horizon, "dt_s": cfg.dt, "rows": rows}


def main(argv: Sequence[str] | None = None) -> dict:
    from pendjax import storage as io

    p = argparse.ArgumentParser(prog="pendjax bench tune", description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("results") / "bench_tune.json")
    p.add_argument("--batch", type=int, default=1024)
    p.add_argument("--steps", type=int, default=5, help="optimiser steps to time (default 5)")
    p.add_argument("--horizon", type=float, default=2.0)
    args = p.parse_args(argv)
    jax.config.update("jax_enable_x64", True)
    res = run(args.batch, args.steps, args.horizon)
    for name, r in res["rows"].items():
        mb = r["temp_bytes"] / 2**20 if r["temp_bytes"] is not None else float("nan")
        print(
            f"{name:>14}: compile {r['compile_s']:.1f} s, step {r['step_s_median']:.3f} s (median of "
            f"{r['timed_steps']}), {r['steps_per_s']:.2f} steps/s, 300 steps ≈ {r['implied_300_steps_s']:.0f} s "
            f"(implied), temporaries {mb:.0f} MB"
        )
    io.save_json(args.out, {"benchmark": "tune", **res, "metadata": io.run_metadata()})
    print(f"wrote {args.out}")
    return res


if __name__ == "__main__":
    main(sys.argv[1:])
