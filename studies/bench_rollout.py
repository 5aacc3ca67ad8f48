"""Rollout benchmark: state-steps per second of the batched closed loop, and its gradient.

The closed loop is the 000 cart-rod under pole placement (all poles at -10)
saturated at 0.45 N, RK4 at dt = 1 ms for 2000 steps (2 s), initial angles
drawn in ±0.3 rad. Measured in one process, side by side:

* pendjax ``simulate`` / ``simulate_batch`` (final state only, ``save_every = n_steps``)
  as a user calls it (component layout, fast sin/cos, split over the local
  devices), and with each of those switched off in turn; at batch 1 also
  inside the user's own ``jit`` (the boundary checks then run once);
* the same loop hand-written as plain ``jit(vmap(scan))`` (the baseline a JAX
  user would write; its final states are compared with pendjax's);
* the same loop hand-vectorised in numpy (RK4 over a (B,) batch);
* scipy ``solve_ivp`` (RK45 defaults, and DOP853 at rtol 1e-10) and
  python-control ``input_output_response``, one trajectory each;
* reverse-mode gradients of a batch-mean quadratic cost w.r.t. K, with and
  without ``jax.checkpoint`` and in both layouts: time and XLA's temporary
  memory; forward mode (one jvp, and the 4-column Jacobian) beside them;
  sharded against one-device gradients where there are several devices.

Times are medians over repeats, compilation timed separately: for the
forward rows the first call (boundary checks, tracing, compiling, one run),
for the gradients ``lower(...).compile()``. A second table (and the JSON's
``"compile"``) puts the compile and run seconds of pendjax's forward rollout
and of its gradient beside the plain scan's and its plain ``jax.grad``, with
the ratios (issue 26 asks for a compile within 1.5× the plain scan's);
``--compile`` runs only that comparison, at the issue's configuration
(batch 1024, 2000 steps, float64, the checkpointed gradient). Set
``PENDJAX_COMPILATION_CACHE=0`` for compile figures (the ``pendjax`` command
keeps programs in JAX's persistent cache otherwise). Writes JSON (default
``results/bench_rollout.json``) and prints the tables.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

U_MAX = 0.45
DT = 1e-3


def _median_time(fn, repeats, warmup=False):
    if warmup:
        jax.block_until_ready(fn())
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(fn())
        times.append(time.perf_counter() - t)
    return float(np.median(times)), times


def _setup(dtype, batch, seed=0):
    import pendjax as pj
    from pendjax.design import place
    from pendjax.plants import cartpole_000

    plant = cartpole_000()
    A, B = pj.linearize(plant)
    K = place(A, B, [-10.0] * 4)
    controller = pj.StateFeedback(K=K, saturation=pj.Clip(U_MAX))
    theta = jax.random.uniform(jax.random.PRNGKey(seed), (batch,), minval=-0.3, maxval=0.3)
    x0 = jnp.zeros((batch, 4)).at[:, 1].set(theta).astype(dtype)
    return plant, controller, x0


def _plain_step(M, m, l, J, g, K):
    """One RK4 step of the cart-pole under ``u = clip(-K x)``, the equations inline (``K``: shape (4,))."""

    def f(x):
        u = jnp.clip(-(K @ x), -U_MAX, U_MAX)
        s, c = jnp.sin(x[1]), jnp.cos(x[1])
        ml, Jp, mt = m * l, J + m * l * l, M + m
        r1 = u + ml * s * x[3] ** 2
        r2 = ml * g * s
        det = mt * Jp - (ml * c) ** 2
        return jnp.stack([x[2], x[3], (Jp * r1 - ml * c * r2) / det, (mt * r2 - ml * c * r1) / det])

    def step(x, _):
        k1 = f(x)
        k2 = f(x + 0.5 * DT * k1)
        k3 = f(x + 0.5 * DT * k2)
        k4 = f(x + DT * k3)
        return x + DT / 6 * (k1 + 2 * k2 + 2 * k3 + k4), None

    return step


def _plain_rollout(plant, K, n_steps):
    """The hand-written baseline: the cart-pole equations inline, jit(vmap(scan)), the values as constants."""
    step = _plain_step(plant.M, plant.m, plant.l, plant.J, plant.g, jnp.asarray(K)[0])
    return jax.jit(jax.vmap(lambda x0: jax.lax.scan(step, x0, None, length=n_steps)[0]))


def _plain_cost(plant, n_steps):
    """The gradient baseline: the batch-mean quadratic cost of pendjax's gradient rows over the hand-written
    loop (every state recorded, ``x0`` included), ``K -> cost`` for a fixed batch of initial states."""

    def cost(K, x0):
        step = _plain_step(plant.M, plant.m, plant.l, plant.J, plant.g, K[0])

        def one(x):
            _, xs = jax.lax.scan(lambda x, _: (step(x, None)[0],) * 2, x, None, length=n_steps)
            xs = jnp.concatenate([x[None], xs])
            return jnp.sum(xs[..., 1] ** 2 + 0.1 * xs[..., 0] ** 2) * DT

        return jnp.mean(jax.vmap(one)(x0))

    return cost


def _numpy_rhs(plant, K):
    """The closed loop in numpy, for one state (4,) or a batch laid out as (4, B)."""
    M, m, l, J, g = plant.M, plant.m, plant.l, plant.J, plant.g
    ml, Jp, mt = m * l, J + m * l * l, M + m

    def f(x):
        u = np.clip(-(K @ x), -U_MAX, U_MAX)
        s, c = np.sin(x[1]), np.cos(x[1])
        r1 = u + ml * s * x[3] ** 2
        r2 = ml * g * s
        det = mt * Jp - (ml * c) ** 2
        return np.stack([x[2], x[3], (Jp * r1 - ml * c * r2) / det, (mt * r2 - ml * c * r1) / det])

    return f


def _numpy_rollout(plant, K, x0, n_steps):
    f = _numpy_rhs(plant, np.asarray(K)[0])
    x = np.asarray(x0, dtype=float).T.copy()
    for _ in range(n_steps):
        k1 = f(x)
        k2 = f(x + 0.5 * DT * k1)
        k3 = f(x + 0.5 * DT * k2)
        k4 = f(x + DT * k3)
        x = x + DT / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x.T


def _scipy_one(plant, K, x0, n_steps, **kw):
    from scipy.integrate import solve_ivp

    f = _numpy_rhs(plant, np.asarray(K)[0])
    sol = solve_ivp(lambda t, x: f(x), (0.0, n_steps * DT), np.asarray(x0, float), **kw)
    return sol.y[:, -1]


def _control_one(plant, K, x0, n_steps):
    import control

    f = _numpy_rhs(plant, np.asarray(K)[0])
    sys_ = control.nlsys(lambda t, x, u, params: f(x), None, inputs=0, states=4, outputs=4, name="closed_loop")
    T = np.arange(n_steps + 1) * DT
    return control.input_output_response(sys_, T, 0, X0=np.asarray(x0, float)).states[:, -1]


def _variants(plant, controller, x0, batch, n_steps, dtype):
    """pendjax as a user would call it, and with each speed-up switched off, for the same rollout."""
    import pendjax as pj
    from pendjax import fastmath

    def batch_call(**kw):
        return lambda: (
            pj.simulate_batch(plant, controller, x0, n_steps=n_steps, save_every=n_steps, dtype=dtype, **kw).xs
        )

    if batch == 1:
        jitted = jax.jit(
            lambda K, x: (
                pj.simulate(plant, controller.replace(K=K), x, n_steps=n_steps, save_every=n_steps, dtype=dtype).xs
            )
        )
        return {
            "pendjax": lambda: (
                pj.simulate(plant, controller, x0[0], n_steps=n_steps, save_every=n_steps, dtype=dtype).xs
            ),
            "pendjax inside the user's jit": lambda: jitted(controller.K, x0[0]),
        }

    def trig_off():
        with fastmath.fast_trig(False):
            return batch_call()()

    return {
        "pendjax": batch_call(),
        "pendjax, layout='vmap'": batch_call(layout="vmap"),
        "pendjax, fast trig off": trig_off,
        "pendjax, one device": batch_call(shard=False),
    }


def run(
    batches: Sequence[int],
    n_steps: int,
    repeats: int,
    grad_batches: Sequence[int],
    grad_configs: Sequence[tuple[str, bool]] = (("auto", True), ("auto", False), ("vmap", True)),
    forward_mode: bool = True,
    dtypes: Sequence[Any] = (jnp.float64, jnp.float32),
    oracles: bool = True,
    variants: bool = True,
) -> tuple[list[dict[str, Any]], list[dict[str, Any]], dict[str, float]]:
    """Forward rows (per dtype, batch and implementation), gradient rows and the agreement checks.

    ``oracles``: also numpy, scipy and python-control; ``variants``: also pendjax with each speed-up off.
    """
    import pendjax as pj

    rows, checks = [], {}
    for dtype in dtypes:
        name = jnp.dtype(dtype).name
        for batch in batches:
            plant, controller, x0 = _setup(dtype, batch)
            plain = _plain_rollout(plant, controller.K.astype(dtype), n_steps)
            t0 = time.perf_counter()
            ref = jax.block_until_ready(plain(x0))
            compile_plain = time.perf_counter() - t0
            t_plain, _ = _median_time(lambda: plain(x0), repeats)
            work = batch * n_steps
            impls = _variants(plant, controller, x0, batch, n_steps, dtype)
            if not variants:
                impls = {"pendjax": impls["pendjax"]}
            for impl, fn in impls.items():
                t0 = time.perf_counter()
                out = jax.block_until_ready(fn())
                compile_s = time.perf_counter() - t0
                t, _ = _median_time(fn, repeats)
                final = np.asarray(out[..., -1, :], dtype=float).reshape(batch, 4)
                ref64 = np.asarray(ref, dtype=float)
                checks[f"{name}_b{batch}_{impl}_max_rel_diff_vs_plain"] = float(
                    np.max(np.abs(final - ref64) / (1.0 + np.abs(ref64)))
                )
                rows.append(
                    {
                        "impl": impl,
                        "dtype": name,
                        "batch": batch,
                        "seconds": t,
                        "compile_s": compile_s,
                        "state_steps_per_s": work / t,
                    }
                )
            rows.append(
                {
                    "impl": "plain jit+vmap",
                    "dtype": name,
                    "batch": batch,
                    "seconds": t_plain,
                    "compile_s": compile_plain,
                    "state_steps_per_s": work / t_plain,
                }
            )

    if oracles:
        rows += _oracle_rows(batches, n_steps, repeats)

    grads: list[dict[str, Any]] = []
    plain_gradients: dict[int, dict[str, float]] = {}
    for batch in grad_batches:
        for layout, ckpt in grad_configs:
            plant, controller, x0 = _setup(jnp.float64, batch)

            def cost(K):
                traj = pj.simulate_batch(
                    plant, controller.replace(K=K), x0, n_steps=n_steps, checkpoint=ckpt, layout=layout
                )
                return jnp.mean(jnp.sum(traj.xs[..., 1] ** 2 + 0.1 * traj.xs[..., 0] ** 2, axis=-1) * DT)

            grad_fn = jax.jit(jax.grad(cost))
            fwd_fn = jax.jit(cost)
            # Forward mode: one directional derivative (a jvp) and the full Jacobian (one jvp per gain).
            direction = jnp.ones_like(controller.K)
            jvp_fn = jax.jit(lambda K: jax.jvp(cost, (K,), (direction,))[1])
            jacfwd_fn = jax.jit(jax.jacfwd(cost))
            t0 = time.perf_counter()
            compiled = grad_fn.lower(controller.K).compile()
            compile_s = time.perf_counter() - t0
            mem = compiled.memory_analysis()
            t0 = time.perf_counter()
            fwd_compiled = fwd_fn.lower(controller.K).compile()
            fwd_compile_s = time.perf_counter() - t0
            fwd_mem = fwd_compiled.memory_analysis()
            for fn in (grad_fn, fwd_fn) + ((jvp_fn, jacfwd_fn) if forward_mode else ()):
                jax.block_until_ready(fn(controller.K))
            t_grad, _ = _median_time(lambda: grad_fn(controller.K), repeats)
            t_fwd, _ = _median_time(lambda: fwd_fn(controller.K), repeats)
            t_jvp = _median_time(lambda: jvp_fn(controller.K), repeats)[0] if forward_mode else float("nan")
            t_jacfwd = _median_time(lambda: jacfwd_fn(controller.K), repeats)[0] if forward_mode else float("nan")
            plain = plain_gradients.get(batch)
            if plain is None:
                plain = plain_gradients[batch] = _plain_gradient(plant, controller.K, x0, n_steps, repeats)
            grads.append(
                {
                    "batch": batch,
                    "layout": layout,
                    "checkpoint": ckpt,
                    "grad_s": t_grad,
                    "forward_s": t_fwd,
                    "forward_compile_s": fwd_compile_s,
                    **plain,
                    "compile_over_plain": compile_s / plain["plain_grad_compile_s"],
                    "grad_over_plain": t_grad / plain["plain_grad_s"],
                    "grad_over_forward": t_grad / t_fwd,
                    "jvp_over_forward": t_jvp / t_fwd,
                    "jacfwd_over_forward": t_jacfwd / t_fwd,
                    "compile_s": compile_s,
                    "grad_temp_bytes": int(mem.temp_size_in_bytes) if mem else None,
                    "forward_temp_bytes": int(fwd_mem.temp_size_in_bytes) if fwd_mem else None,
                }
            )
    sharded = _sharded_gradient_check(n_steps) if len(jax.local_devices()) > 1 else None
    if sharded is not None:
        checks["gradient_sharded_vs_one_device_max_rel_diff"] = sharded
    return rows, grads, checks


def _oracle_rows(batches, n_steps, repeats):
    """numpy, scipy and python-control in float64, as a user would run them."""
    rows = []
    plant, controller, x0 = _setup(jnp.float64, max(b for b in batches if b <= 1024))
    b_np = x0.shape[0]
    t_np, _ = _median_time(lambda: _numpy_rollout(plant, controller.K, x0, n_steps), max(1, repeats // 2), warmup=True)
    rows.append(
        {
            "impl": "numpy vectorised",
            "dtype": "float64",
            "batch": b_np,
            "seconds": t_np,
            "state_steps_per_s": b_np * n_steps / t_np,
        }
    )
    for label, kw in [
        ("scipy solve_ivp RK45 (defaults)", {}),
        ("scipy solve_ivp DOP853 rtol 1e-10", dict(method="DOP853", rtol=1e-10, atol=1e-12)),
    ]:
        t, _ = _median_time(
            lambda: _scipy_one(plant, controller.K, x0[0], n_steps, **kw), max(1, repeats // 2), warmup=True
        )
        rows.append({"impl": label, "dtype": "float64", "batch": 1, "seconds": t, "state_steps_per_s": n_steps / t})
    t, _ = _median_time(lambda: _control_one(plant, controller.K, x0[0], n_steps), 1, warmup=True)
    rows.append(
        {
            "impl": "python-control input_output_response",
            "dtype": "float64",
            "batch": 1,
            "seconds": t,
            "state_steps_per_s": n_steps / t,
        }
    )
    return rows


def _plain_gradient(plant, K, x0, n_steps, repeats):
    """Compile seconds (trace, lower, compile) and median run seconds of the plain loop's cost and gradient."""
    cost = _plain_cost(plant, n_steps)
    out = {}
    for name, fn in (("plain_cost", jax.jit(cost)), ("plain_grad", jax.jit(jax.grad(cost)))):
        t0 = time.perf_counter()
        compiled = fn.lower(K, x0).compile()
        out[f"{name}_compile_s"] = time.perf_counter() - t0
        jax.block_until_ready(compiled(K, x0))
        out[f"{name}_s"] = _median_time(lambda: compiled(K, x0), repeats)[0]
    return out


def _sharded_gradient_check(n_steps):
    """Relative difference of the gradient split over the local devices and on one device."""
    import pendjax as pj

    plant, controller, x0 = _setup(jnp.float64, 256)

    def cost(K, shard):
        traj = pj.simulate_batch(plant, controller.replace(K=K), x0, n_steps=n_steps, checkpoint=True, shard=shard)
        return jnp.mean(traj.xs[..., 1] ** 2)

    g1 = jax.grad(cost)(controller.K, True)
    g0 = jax.grad(cost)(controller.K, False)
    return float(jnp.max(jnp.abs(g1 - g0)) / jnp.max(jnp.abs(g0)))


def compile_rows(rows: Sequence[dict[str, Any]], grads: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Compile and run seconds of pendjax's forward rollout and of its gradient beside the plain loop's, with
    the ratios (pendjax / plain; issue 26 asks for a compile ratio within 1.5)."""
    by_key = {(r["impl"], r["dtype"], r["batch"]): r for r in rows}
    out = []
    for r in rows:
        plain = by_key.get(("plain jit+vmap", r["dtype"], r["batch"]))
        if r["impl"] == "plain jit+vmap" or plain is None or "compile_s" not in r:
            continue
        out.append(
            {
                "what": f"forward: {r['impl']}",
                "dtype": r["dtype"],
                "batch": r["batch"],
                "compile_s": r["compile_s"],
                "plain_compile_s": plain["compile_s"],
                "compile_ratio": r["compile_s"] / plain["compile_s"],
                "run_s": r["seconds"],
                "plain_run_s": plain["seconds"],
                "run_ratio": r["seconds"] / plain["seconds"],
            }
        )
    for g in grads:
        what = f"gradient: layout {g['layout']}, checkpoint {g['checkpoint']}"
        out.append(
            {
                "what": what,
                "dtype": "float64",
                "batch": g["batch"],
                "compile_s": g["compile_s"],
                "plain_compile_s": g["plain_grad_compile_s"],
                "compile_ratio": g["compile_over_plain"],
                "run_s": g["grad_s"],
                "plain_run_s": g["plain_grad_s"],
                "run_ratio": g["grad_over_plain"],
            }
        )
    return out


def _print(rows, grads, checks):
    by_key = {(r["impl"], r["dtype"], r["batch"]): r for r in rows}
    print(f"{'implementation':<40} {'dtype':<8} {'batch':>7} {'state-steps/s':>14} {'pendjax ×':>10}")
    for r in rows:
        ours = by_key.get(("pendjax", r["dtype"], r["batch"])) or by_key.get(("pendjax", "float64", 1))
        ratio = ours["state_steps_per_s"] / r["state_steps_per_s"]
        print(f"{r['impl']:<40} {r['dtype']:<8} {r['batch']:>7} {r['state_steps_per_s']:>14.3e} {ratio:>10.2f}")
    print(
        "\n(pendjax × = how many times faster pendjax is at the same dtype and batch; for scipy and "
        "python-control, against pendjax at batch 1)\n"
    )
    print(
        f"{'gradient':<9} {'batch':>6} {'layout':>7} {'ckpt':>5} {'grad [s]':>9} {'grad/fwd':>9} {'jvp/fwd':>8} "
        f"{'jacfwd/fwd':>10} {'temp MB':>8}"
    )
    for g in grads:
        mb = g["grad_temp_bytes"] / 2**20 if g["grad_temp_bytes"] is not None else float("nan")
        print(
            f"{'':<9} {g['batch']:>6} {g['layout']:>7} {str(g['checkpoint']):>5} {g['grad_s']:>9.4f} "
            f"{g['grad_over_forward']:>9.2f} {g['jvp_over_forward']:>8.2f} {g['jacfwd_over_forward']:>10.2f} {mb:>8.1f}"
        )
    print(
        "\ncompile [s] (first call: trace, compile and one run; gradients: trace and compile) and run [s] "
        "(median), pendjax beside the plain jit(vmap(scan)) of the same loop:"
    )
    print(
        f"{'what':<44} {'dtype':<8} {'batch':>6} {'compile':>8} {'plain':>7} {'ratio':>6} {'run':>8} {'plain':>8} "
        f"{'ratio':>6}"
    )
    for r in compile_rows(rows, grads):
        print(
            f"{r['what']:<44} {r['dtype']:<8} {r['batch']:>6} {r['compile_s']:>8.2f} {r['plain_compile_s']:>7.2f} "
            f"{r['compile_ratio']:>6.2f} {r['run_s']:>8.4f} {r['plain_run_s']:>8.4f} {r['run_ratio']:>6.2f}"
        )
    print("\nchecks (final states against plain, max relative difference; sharded gradient):")
    for k, v in checks.items():
        print(f"  {k}: {v:.2e}")


def main(argv: Sequence[str] | None = None) -> dict:
    from pendjax import storage as io

    p = argparse.ArgumentParser(prog="pendjax bench", description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("results") / "bench_rollout.json")
    p.add_argument("--quick", action="store_true", help="small batches and few steps (a smoke run)")
    p.add_argument("--repeats", type=int, default=None)
    p.add_argument(
        "--compile",
        action="store_true",
        help="only the compile comparison of issue 26: batch 1024, 2000 steps, float64, the forward rollout and "
        "its checkpointed gradient beside the plain scan (no other implementations, no other batches)",
    )
    args = p.parse_args(argv)
    jax.config.update("jax_enable_x64", True)
    batches: tuple[int, ...]
    dtypes = (jnp.float64, jnp.float32)
    oracles = True
    if args.compile:
        batches, n_steps, repeats, grad_batches = (1024,), 2000, args.repeats or 5, (1024,)
        dtypes, oracles = (jnp.float64,), False
    elif args.quick:
        batches, n_steps, repeats, grad_batches = (1, 256), 200, args.repeats or 2, (64,)
    else:
        batches, n_steps, repeats, grad_batches = (1, 1024, 16384, 65536), 2000, args.repeats or 5, (1024,)
    devices = jax.local_devices()
    print(f"devices: {len(devices)} × {devices[0].device_kind} ({devices[0].platform})\n")
    configs: tuple[tuple[str, bool], ...] = (("auto", True), ("auto", False), ("vmap", True))
    if args.quick:
        configs = (("auto", True), ("auto", False))
    elif args.compile:
        configs = (("auto", True),)
    rows, grads, checks = run(
        batches,
        n_steps,
        repeats,
        grad_batches,
        configs,
        forward_mode=not (args.quick or args.compile),
        dtypes=dtypes,
        oracles=oracles,
        variants=not args.compile,
    )
    _print(rows, grads, checks)
    io.save_json(
        args.out,
        {
            "benchmark": "rollout",
            "n_steps": n_steps,
            "dt": DT,
            "devices": len(devices),
            "device_kind": devices[0].device_kind,
            "rows": rows,
            "gradients": grads,
            "compile": compile_rows(rows, grads),
            "compilation_cache": jax.config.jax_compilation_cache_dir or None,
            "checks": checks,
            "metadata": io.run_metadata(),
        },
    )
    print(f"\nwrote {args.out}")
    return {"rows": rows, "gradients": grads, "compile": compile_rows(rows, grads), "checks": checks}


if __name__ == "__main__":
    main(sys.argv[1:])
