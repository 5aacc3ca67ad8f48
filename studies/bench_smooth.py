"""Where tuning spends its time: smooth surrogates, the gradient step, call and compile overheads.

Measured in one process, side by side (``pendjax bench smooth``):

1. **Saturation kinds.** The 000 cart-rod under all poles at -10 (the
   rollout benchmark's loop), 0.45 N, RK4 at 1 ms, 2000 steps, final state
   only, through the public ``simulate_batch`` at batch 16384 (``--batch``):
   the hard clip, the tanh knee (sharpness 1) and the softplus clip
   (sharpness 20, the tuning default), each with pendjax's fast kernels and
   with JAX's own functions (``fastmath.fast_smooth(False)``), float64 and
   float32; beside them the same loop hand-written in C (GCC, libmvec,
   OpenMP on every core) where a C compiler is present.
2. **The gradient step.** The main job's problem (``pendjax tune``'s
   default: 000 LQR weights, ITAE, softplus limit) at batch 1024, 2 s at
   1 ms, checkpointed: ``value_and_grad`` of its loss, forward mode
   (``jacfwd``) against reverse mode, and the whole optimiser step, each
   beside the hard-clip forward pass of the same batch (final state only),
   the smooth forward pass alone (twice it is the floor of a checkpointed
   gradient) and the smooth loss; and the gradient with the polynomial
   limit (the config's ``saturation = "polynomial"``).
3. **Call overhead.** Eager ``simulate`` at batch 1, by default and with
   ``fold_parameters=True``, against plain ``jit`` loops with the values as
   constants and as arguments, ``jit(simulate)`` with the plant and
   controller as arguments, and pendjax inside the user's ``jit``.

The second-run speed-up of the compilation cache is measured by
``--cache`` (two ``pendjax tune`` processes on a fresh cache folder, and one
with the cache off). Medians over repeats; JSON to
``results/bench_smooth.json`` with the device kind.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

U_MAX = 0.45
DT = 1e-3
KINDS = (("hard", None), ("tanh", 1.0), ("softplus", 20.0), ("algebraic", 20.0), ("polynomial", 20.0))


#: The timed rows of the gradient part, each also given over the hard forward pass.
_GRADIENT_ROWS = (
    "smooth_forward_final_state",
    "smooth_loss",
    "value_and_grad_reverse",
    "value_and_grad_reverse_polynomial",
    "grad_forward_mode",
    "tuning_step",
    "tuning_step_previous_defaults",
)


def _median(fn, repeats):
    """Median seconds of ``repeats`` calls after one warm-up call."""
    from .bench_rollout import _median_time

    return _median_time(fn, repeats, warmup=True)[0]


def _loop(dtype, batch, seed=0):
    import pendjax as pj
    from pendjax.design import place
    from pendjax.plants import cartpole_000

    plant = cartpole_000()
    A, B = pj.linearize(plant)
    K = place(A, B, [-10.0] * 4)
    theta = jax.random.uniform(jax.random.PRNGKey(seed), (batch,), minval=-0.3, maxval=0.3)
    x0 = jnp.zeros((batch, 4)).at[:, 1].set(theta).astype(dtype)
    return plant, K, x0


def saturation_kinds(batch: int, n_steps: int, repeats: int, c_reference: bool = True) -> list[dict[str, Any]]:
    """State-steps/s of each saturation kind, fast kernels on and off, float64 and float32, and C."""
    import pendjax as pj
    from pendjax import fastmath
    from pendjax.actuators import saturation

    from . import _c_reference

    rows: list[dict[str, Any]] = []
    for dtype in (jnp.float64, jnp.float32):
        name = jnp.dtype(dtype).name
        plant, K, x0 = _loop(dtype, batch)
        for kind, sharpness in KINDS:
            # Every kind but "hard" comes with its sharpness.
            sat = saturation(kind, U_MAX) if sharpness is None else saturation(kind, U_MAX, sharpness)
            ctrl = pj.StateFeedback(K=K, saturation=sat)
            for fast in (True, False) if kind in ("tanh", "softplus") else (True,):

                def run():
                    with fastmath.fast_smooth(fast):
                        return pj.simulate_batch(plant, ctrl, x0, n_steps=n_steps, save_every=n_steps, dtype=dtype).xs

                t = _median(run, repeats)
                rows.append(
                    {
                        "impl": "pendjax" if fast else "pendjax, JAX's own functions",
                        "kind": kind,
                        "sharpness": sharpness,
                        "dtype": name,
                        "batch": batch,
                        "seconds": t,
                        "state_steps_per_s": batch * n_steps / t,
                    }
                )
        if c_reference and _c_reference.available():
            threads = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
            for kind, sharpness in KINDS[:3]:
                exe = _c_reference.build(np.asarray(K)[0], name, kind)
                t, _ = _c_reference.run(exe, batch, n_steps, repeats, U_MAX, sharpness or 1.0, threads)
                rows.append(
                    {
                        "impl": f"C (gcc -O3 -ffast-math, libmvec, {threads} threads)",
                        "kind": kind,
                        "sharpness": sharpness,
                        "dtype": name,
                        "batch": batch,
                        "seconds": t,
                        "state_steps_per_s": batch * n_steps / t,
                    }
                )
    hard = {r["dtype"]: r for r in rows if r["impl"] == "pendjax" and r["kind"] == "hard"}
    for r in rows:
        r["vs_pendjax_hard"] = r["state_steps_per_s"] / hard[r["dtype"]]["state_steps_per_s"]
    return rows


def gradient_step(batch: int, horizon: float, repeats: int) -> dict[str, Any]:
    """The main job's loss: its gradient (reverse and forward mode) and optimiser step against forward passes."""
    import optax

    import pendjax as pj
    from pendjax.tune import DEFAULT_TUNE, TuneConfig

    cfg = TuneConfig.from_dict(dict(DEFAULT_TUNE, batch=batch, horizon=horizon))
    problem = cfg.problem()
    params = problem.family.init(**cfg.init)
    x0 = problem.sample_x0(jax.random.PRNGKey(0), batch)
    hard = problem.family.build(params, smooth=False)
    n_steps = problem.n_steps
    out: dict[str, Any] = {"batch": batch, "horizon_s": horizon, "dt_s": problem.dt, "n_steps": n_steps}

    def timed(label, fn):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        compile_s = time.perf_counter() - t0
        out[label] = {"seconds": _median(fn, repeats), "first_call_s": compile_s}

    timed(
        "hard_forward_final_state",
        lambda: pj.simulate_batch(problem.plant, hard, x0, n_steps=n_steps, save_every=n_steps, dt=problem.dt).xs,
    )
    # The smooth step alone: a checkpointed reverse pass runs it twice (forward, then rematerialised) before
    # its transpose, so twice this over the hard forward pass is a floor for the gradient's ratio.
    smooth = problem.family.build(params, smooth=True)
    timed(
        "smooth_forward_final_state",
        lambda: pj.simulate_batch(problem.plant, smooth, x0, n_steps=n_steps, save_every=n_steps, dt=problem.dt).xs,
    )
    loss = jax.jit(problem.loss)
    timed("smooth_loss", lambda: loss(params, x0))
    value_and_grad = jax.jit(jax.value_and_grad(problem.loss))
    timed("value_and_grad_reverse", lambda: value_and_grad(params, x0))
    # The same with the cheapest smooth limit (the config's saturation), same parameters and states.
    problem_poly = TuneConfig.from_dict(
        dict(DEFAULT_TUNE, batch=batch, horizon=horizon, saturation="polynomial")
    ).problem()
    value_and_grad_poly = jax.jit(jax.value_and_grad(problem_poly.loss))
    timed("value_and_grad_reverse_polynomial", lambda: value_and_grad_poly(params, x0))
    jacfwd = jax.jit(jax.jacfwd(problem.loss))
    timed("grad_forward_mode", lambda: jacfwd(params, x0))
    opt = optax.chain(optax.clip_by_global_norm(cfg.clip_norm), optax.adam(cfg.lr))

    def step_body(p, s, k):
        xk = problem.sample_x0(jax.random.fold_in(jax.random.PRNGKey(0), k), batch)
        value, grads = jax.value_and_grad(problem.loss)(p, xk)
        updates, s = opt.update(grads, s, p)
        return optax.apply_updates(p, updates), s, value

    step = jax.jit(step_body)
    state = opt.init(params)
    timed("tuning_step", lambda: step(params, state, 1))

    # The same step as the previous release ran it: JAX's own smooth functions, no split of 1024 rollouts.
    from pendjax import fastmath
    from pendjax.sim import layout

    step_before = jax.jit(lambda p, s, k: step_body(p, s, k))  # its own trace, under the switches below

    threshold = layout.MIN_PER_DEVICE
    try:
        layout.MIN_PER_DEVICE = 2048
        with fastmath.fast_smooth(False):
            timed("tuning_step_previous_defaults", lambda: step_before(params, state, 1))
    finally:
        layout.MIN_PER_DEVICE = threshold
    out["tuning_step_speedup"] = out["tuning_step_previous_defaults"]["seconds"] / out["tuning_step"]["seconds"]
    ref = out["hard_forward_final_state"]["seconds"]
    for key in _GRADIENT_ROWS:
        out[key]["over_hard_forward"] = out[key]["seconds"] / ref
    out["checkpointed_gradient_floor_over_hard_forward"] = 2.0 * out["smooth_forward_final_state"]["over_hard_forward"]
    g_rev = value_and_grad(params, x0)[1]
    g_fwd = jacfwd(params, x0)
    out["forward_vs_reverse_max_rel_diff"] = float(
        max(
            np.max(np.abs(np.asarray(a) - np.asarray(b))) / max(np.max(np.abs(np.asarray(b))), 1e-300)
            for a, b in zip(jax.tree.leaves(g_fwd), jax.tree.leaves(g_rev))
        )
    )
    return out


def _plain_rollout_with_arguments(n_steps):
    """:func:`bench_rollout._plain_rollout`'s loop with the plant's values and K as arguments, not constants."""
    from .bench_rollout import _plain_step

    def run(M, m, l, J, g, K, x0):
        step = _plain_step(M, m, l, J, g, K)
        return jax.vmap(lambda x: jax.lax.scan(step, x, None, length=n_steps)[0])(x0)

    return jax.jit(run)


def call_overhead(n_steps: int, repeats: int) -> dict[str, dict[str, float]]:
    """Eager ``simulate`` at batch 1 against plain ``jit`` loops (values as constants, values as arguments).

    "values as arguments" is what any jitted loop that takes the plant and gain as inputs compiles to: XLA's
    CPU backend then threads them through the while loop and runs it step by step (see docs/benchmarks.md);
    the eager call's own checks and dispatch are the difference to ``jit(simulate)`` with the same arguments.
    """
    import pendjax as pj

    from .bench_rollout import _plain_rollout

    out = {}
    for dtype in (jnp.float64, jnp.float32):
        plant, K, x0 = _loop(dtype, 1)
        ctrl = pj.StateFeedback(K=K, saturation=pj.Clip(U_MAX))
        plain = _plain_rollout(plant, K.astype(dtype), n_steps)
        plain_args = _plain_rollout_with_arguments(n_steps)
        values = [jnp.asarray(getattr(plant, name), dtype) for name in ("M", "m", "l", "J", "g")]
        K_row = jnp.asarray(K, dtype)[0]
        inside = jax.jit(
            lambda K_, x: pj.simulate(plant, ctrl.replace(K=K_), x, n_steps=n_steps, save_every=n_steps).xs
        )
        jit_args = jax.jit(lambda p, c, x: pj.simulate(p, c, x, n_steps=n_steps, save_every=n_steps).xs)
        x = x0[0]
        t_eager = _median(lambda: pj.simulate(plant, ctrl, x, n_steps=n_steps, save_every=n_steps).xs, repeats)
        t_folded = _median(
            lambda: pj.simulate(plant, ctrl, x, n_steps=n_steps, save_every=n_steps, fold_parameters=True).xs, repeats
        )
        t_plain = _median(lambda: plain(x0), repeats)
        t_plain_args = _median(lambda: plain_args(*values, K_row, x0), repeats)
        t_jit_args = _median(lambda: jit_args(plant, ctrl, x), repeats)
        t_inside = _median(lambda: inside(K, x), repeats)
        out[jnp.dtype(dtype).name] = {
            "eager_simulate_ms": 1e3 * t_eager,
            "plain_jit_ms": 1e3 * t_plain,
            "plain_jit_arguments_ms": 1e3 * t_plain_args,
            "jit_simulate_arguments_ms": 1e3 * t_jit_args,
            "eager_folded_ms": 1e3 * t_folded,
            "inside_user_jit_ms": 1e3 * t_inside,
            "eager_minus_plain_ms": 1e3 * (t_eager - t_plain),
            "eager_minus_jit_simulate_arguments_ms": 1e3 * (t_eager - t_jit_args),
            "folded_minus_plain_ms": 1e3 * (t_folded - t_plain),
        }
    return out


def compilation_cache(steps: int = 20) -> dict[str, float]:
    """Wall time of ``pendjax tune`` three times: cache off, then twice on one fresh cache folder."""
    results = {}
    with tempfile.TemporaryDirectory(prefix="pendjax_cache_bench_") as tmp:
        for label, setting in (
            ("cache off", "0"),
            ("first run, empty cache", tmp + "/cache"),
            ("second run, same cache", tmp + "/cache"),
        ):
            env = dict(os.environ, PENDJAX_COMPILATION_CACHE=setting)
            out = Path(tmp) / label.replace(" ", "_").replace(",", "")
            t = time.perf_counter()
            subprocess.run(
                [
                    sys.executable,
                    "-m",
                    "pendjax.cli",
                    "tune",
                    "--out",
                    str(out),
                    "--no-progress",
                    "--set",
                    f"steps={steps}",
                ],
                check=True,
                capture_output=True,
                env=env,
            )
            results[label] = time.perf_counter() - t
    results["second_over_first"] = results["second run, same cache"] / results["first run, empty cache"]
    return results


def _print(res):
    if "saturation" in res:
        print(f"{'implementation':<44} {'kind':<9} {'dtype':<8} {'state-steps/s':>14} {'÷ hard':>7}")
        for r in res["saturation"]:
            print(
                f"{r['impl']:<44} {r['kind']:<9} {r['dtype']:<8} {r['state_steps_per_s']:>14.3e} "
                f"{r['vs_pendjax_hard']:>7.2f}"
            )
    if "gradient" in res:
        g = res["gradient"]
        print(f"\nmain job's loss, batch {g['batch']}, {g['n_steps']} steps (medians, s; ÷ hard forward):")
        print(f"  hard forward, final state   {g['hard_forward_final_state']['seconds']:.4f}")
        for key in _GRADIENT_ROWS:
            print(f"  {key:<34} {g[key]['seconds']:.4f}  ({g[key]['over_hard_forward']:.2f}×)")
        print(
            f"  a checkpointed gradient runs the smooth step twice: floor "
            f"{g['checkpointed_gradient_floor_over_hard_forward']:.2f}× the hard forward pass"
        )
        print(f"  tuning step, previous defaults / now: {g['tuning_step_speedup']:.2f}×")
        print(f"  forward vs reverse gradient: {g['forward_vs_reverse_max_rel_diff']:.1e} max relative difference")
    if "overhead" in res:
        print("\nbatch-1 rollout, 2000 steps (ms):")
        for dt, o in res["overhead"].items():
            print(
                f"  {dt}: eager simulate {o['eager_simulate_ms']:.3f}, with fold_parameters=True "
                f"{o['eager_folded_ms']:.3f}, plain jit (values as constants) {o['plain_jit_ms']:.3f}, plain jit "
                f"(values as arguments) {o['plain_jit_arguments_ms']:.3f}, jit(simulate) (plant and controller "
                f"as arguments) {o['jit_simulate_arguments_ms']:.3f}, inside the user's jit "
                f"{o['inside_user_jit_ms']:.3f}; eager - plain {o['eager_minus_plain_ms']:+.3f}, eager - "
                f"jit(simulate) {o['eager_minus_jit_simulate_arguments_ms']:+.3f}, folded - plain "
                f"{o['folded_minus_plain_ms']:+.3f}"
            )
    if "cache" in res:
        print("\npendjax tune, wall time of the whole process (s):")
        for k, v in res["cache"].items():
            print(f"  {k:<28} {v:.2f}")


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    from pendjax import storage as io

    p = argparse.ArgumentParser(prog="pendjax bench smooth", description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("results") / "bench_smooth.json")
    p.add_argument("--batch", type=int, default=16384, help="batch of the saturation comparison (default 16384)")
    p.add_argument("--grad-batch", type=int, default=1024)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--quick", action="store_true", help="small batches and few steps (a smoke run)")
    p.add_argument("--no-c", action="store_true", help="skip the C reference")
    p.add_argument("--cache", action="store_true", help="also time pendjax tune with and without the compilation cache")
    p.add_argument(
        "--only",
        choices=["saturation", "gradient", "overhead"],
        action="append",
        help="run only these parts (repeatable)",
    )
    args = p.parse_args(argv)
    jax.config.update("jax_enable_x64", True)
    n_steps, horizon = (200, 0.2) if args.quick else (2000, 2.0)
    batch, grad_batch = (256, 64) if args.quick else (args.batch, args.grad_batch)
    parts = set(args.only or ["saturation", "gradient", "overhead"])
    devices = jax.local_devices()
    print(f"devices: {len(devices)} × {devices[0].device_kind} ({devices[0].platform})\n")
    res: dict[str, Any] = {}
    if "saturation" in parts:
        res["saturation"] = saturation_kinds(batch, n_steps, args.repeats, c_reference=not args.no_c)
    if "gradient" in parts:
        res["gradient"] = gradient_step(grad_batch, horizon, args.repeats)
    if "overhead" in parts:
        res["overhead"] = call_overhead(n_steps, max(args.repeats, 50))
    if args.cache:
        res["cache"] = compilation_cache(steps=5 if args.quick else 20)
    _print(res)
    io.save_json(
        args.out,
        {
            "benchmark": "smooth",
            "n_steps": n_steps,
            "dt": DT,
            "devices": len(devices),
            "device_kind": devices[0].device_kind,
            **res,
            "metadata": io.run_metadata(),
        },
    )
    print(f"\nwrote {args.out}")
    return res


if __name__ == "__main__":
    main(sys.argv[1:])
