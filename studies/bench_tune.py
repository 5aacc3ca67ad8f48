"""Tuning benchmark: the optimiser step of an LQR-weight tuning over a large batch.

The 000 LQR study of ``pendjax tune`` at batch 1024, 2 s at 1 ms: compile
time of one step (loss, gradient through 1024 rollouts and the Riccati
solve), the median time of a step, the implied time of a 300-step run, and
XLA's temporary memory of the step with and without ``jax.checkpoint`` on the
rollout. ``--steps`` steps are timed (the 300-step figure is that median ×
300, labelled as such). JSON to ``results/bench_tune.json``.

Beside those hand-written steps (``"rows"``), the JSON's ``"compile"`` (and
the second table) puts, in the same process, the compile seconds and the
median run seconds of a step of

* the training step :func:`pendjax.tune.tune` runs, measured through the
  public API: :func:`pendjax.count_compiles` and JAX's own compile events
  (``jax.monitoring``: tracing, lowering to StableHLO, XLA's compile) around
  ``tune(problem, steps=N, step_control=None, keep="last", ...)`` for the
  compile, a ``callback`` timing the interval between steps for the run
  (the first step, which compiles, and the last, which also runs the
  held-out evaluation, are left out);
* the same with the gain ``K`` (1×4) trained directly (a
  :class:`~pendjax.tune.FunctionFamily` of a ``StateFeedback`` with the LQR
  family's smooth limit): the part of the LQR step that is the Riccati
  solve and its gradient;
* the hand-written ``jax.jit`` step above (checkpointed rollout);
* a plain baseline: ``jax.jit`` of one optax Adam step (with the same
  clipping) on ``jax.value_and_grad`` of the batch-mean ITAE-like cost
  ``Σ t sqrt(x² + θ² + δ²) dt`` of ``jax.vmap(lax.scan)`` rollouts of the
  same cart-pole loop written in plain ``jnp`` (000 plant, RK4, the
  softplus clip at 0.45 N of :func:`pendjax.actuators.saturate_softplus`,
  the initial states drawn in the step), ``K`` the trained parameter; and
  the same with ``jax.checkpoint`` on the scanned step (tune()'s rollouts
  are checkpointed, so its gradient recomputes each step);

with the ratios to the plain step (the first, without checkpointing). Compile seconds are the sum of JAX's
tracing, lowering and XLA-compile events of the step's program (what
``jit(f).lower(...).compile()`` costs), all in one process after the
problem is built (as ``pendjax bench rollout`` measures), JAX's persistent
compilation cache off; the comparison runs first (the hand-written steps
after it find the rollouts' traces in JAX's caches, and so does the
K-trained tune() step after the first: their trace seconds are low).
Lowered StableHLO sizes (lines) of each step's loss and gradient go to
``"hlo_lines"``. The ``"rows"`` entry ``"checkpoint"`` is the comparison's
hand-written step. ``--compile`` runs only the comparison (no
``"no_checkpoint"`` row).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import threading
import time
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

_PHASES = {
    "/jax/core/compile/jaxpr_trace_duration": "trace_s",
    "/jax/core/compile/jaxpr_to_mlir_module_duration": "lower_s",
    "/jax/core/compile/backend_compile_duration": "xla_s",
}
_phase_lock = threading.Lock()
_phase_logs: list[list] = []
_phase_installed = False


def _on_phase(event: str, duration: float, **kwargs: Any) -> None:
    phase = _PHASES.get(event)
    if phase is None:
        return
    with _phase_lock:
        for log in _phase_logs:
            log.append((str(kwargs.get("fun_name", "?")), phase, float(duration)))


class _Phases:
    """JAX's tracing, lowering and compile events inside the block: ``(program name, phase, seconds)``."""

    def __enter__(self) -> list:
        global _phase_installed
        with _phase_lock:
            if not _phase_installed:
                jax.monitoring.register_event_duration_secs_listener(_on_phase)
                _phase_installed = True
            self.log: list = []
            _phase_logs.append(self.log)
        return self.log

    def __exit__(self, *exc: Any) -> None:
        with _phase_lock:
            _phase_logs.remove(self.log)


def _bare(name: str) -> str:
    return name[4:-1] if name.startswith("jit(") and name.endswith(")") else name


def _phase_totals(log: Sequence[tuple], match) -> dict:
    """Seconds per phase of the programs whose name ``match`` accepts (JAX names them ``f`` and ``jit(f)``)."""
    out: dict = defaultdict(float)
    for name, phase, secs in log:
        if match(_bare(name)):
            out[phase] += secs
    out = {k: out.get(k, 0.0) for k in ("trace_s", "lower_s", "xla_s")}
    out["compile_s"] = sum(out.values())
    return out


def _median_step(fn, steps):
    times = []
    for k in range(1, steps + 1):
        t = time.perf_counter()
        jax.block_until_ready(fn(k))
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def _hand_step(problem, opt, batch, ckpt):
    """The hand-written step over pendjax's public rollouts and objective (the first table's rows)."""
    import optax

    def loss(p, x0):
        ctrl = problem.family.build(p, smooth=True)
        return problem.objective(problem.rollouts(ctrl, x0, checkpoint=ckpt), smooth=True)

    def step(p, s, k):
        x0 = problem.sample_x0(jax.random.fold_in(jax.random.PRNGKey(0), k), batch)
        value, grads = jax.value_and_grad(loss)(p, x0)
        updates, s = opt.update(grads, s, p)
        return optax.apply_updates(p, updates), s, value

    return jax.jit(step), loss


def run(batch: int, steps: int, horizon: float, checkpoints: Sequence[bool] = (True, False)) -> dict:
    import optax

    from pendjax.tune import DEFAULT_TUNE, TuneConfig

    cfg = TuneConfig.from_dict(dict(DEFAULT_TUNE, batch=batch, horizon=horizon))
    problem = cfg.problem()
    params = problem.family.init(**cfg.init)
    opt = optax.chain(optax.clip_by_global_norm(cfg.clip_norm), optax.adam(cfg.lr))
    rows = {}
    for ckpt in checkpoints:
        step, _ = _hand_step(problem, opt, batch, ckpt)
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


# ------------------------------------------------------------ the comparison with a plain step (issue 26)


def _plain_loop(plant, u_max, sharpness, dt, n_steps, delta, checkpoint=False):
    """The batch-mean ITAE-like cost of ``K`` over ``jax.vmap(lax.scan)`` rollouts, the cart-pole inline.

    The equations are those of ``pendjax bench rollout``'s plain loop (studies/bench_rollout.py,
    ``_plain_step``, whose clip is the hard one), with the smooth softplus clip tuning descends on.
    ``checkpoint``: ``jax.checkpoint`` on the scanned step (as tune()'s rollouts are checkpointed).
    """
    from pendjax.actuators import saturate_softplus

    M, m, l, J, g = (float(getattr(plant, k)) for k in ("M", "m", "l", "J", "g"))
    ml, Jp, mt = m * l, J + m * l * l, M + m

    def cost(K, x0):
        def f(x):
            u = saturate_softplus(-(K @ x), u_max, sharpness)
            s, c = jnp.sin(x[1]), jnp.cos(x[1])
            r1 = u + ml * s * x[3] ** 2
            r2 = ml * g * s
            det = mt * Jp - (ml * c) ** 2
            return jnp.stack([x[2], x[3], (Jp * r1 - ml * c * r2) / det, (mt * r2 - ml * c * r1) / det])

        def step(carry, i):
            x, j = carry
            k1 = f(x)
            k2 = f(x + 0.5 * dt * k1)
            k3 = f(x + 0.5 * dt * k2)
            k4 = f(x + dt * k3)
            x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            t = (i + 1) * dt
            return (x, j + t * jnp.sqrt(x[0] ** 2 + x[1] ** 2 + delta**2) * dt), None

        def one(x):
            return jax.lax.scan(
                jax.checkpoint(step) if checkpoint else step, (x, jnp.zeros((), x.dtype)), jnp.arange(n_steps)
            )[0][1]

        return jnp.mean(jax.vmap(one)(x0))

    return cost


def _plain(cfg, problem, opt, checkpoint=False):
    """``(plain_step, plain_loss_and_grad, K0)``: the hand-written baseline a JAX user would write."""
    import optax

    import pendjax as pj
    from pendjax.design import lqr

    plant = cfg.make_plant()
    A, B = pj.linearize(plant)
    K0 = jnp.asarray(lqr(A, B, np.diag(cfg.init["Q_diag"]), np.diag(cfg.init["R_diag"])).K)[0]
    lo, hi = jnp.asarray(cfg.x0_low), jnp.asarray(cfg.x0_high)
    cost = _plain_loop(plant, cfg.u_max, cfg.sharpness, cfg.dt, problem.n_steps, problem.objective.delta, checkpoint)
    batch = problem.batch

    def plain_step(K, s, k):
        key = jax.random.fold_in(jax.random.PRNGKey(0), k)
        x0 = lo + (hi - lo) * jax.random.uniform(key, (batch, lo.shape[0]), dtype=lo.dtype)
        value, grads = jax.value_and_grad(cost)(K, x0)
        updates, s = opt.update(grads, s, K)
        return optax.apply_updates(K, updates), s, value

    if checkpoint:
        plain_step.__name__ = plain_step.__qualname__ = "plain_step_checkpointed"
    x0 = jnp.zeros((batch, 4))
    return jax.jit(plain_step), jax.jit(lambda K: jax.value_and_grad(cost)(K, x0)), K0


def _time_jit(fn, args, steps, name):
    """Compile phases (JAX's events) and wall of ``fn.lower(*args).compile()``, and the median run of a step."""
    from pendjax import count_compiles

    with _Phases() as log, count_compiles() as compiles:
        t0 = time.perf_counter()
        compiled = fn.lower(*args).compile()
        wall = time.perf_counter() - t0
    p, s, _ = args
    out = compiled(p, s, 0)
    jax.block_until_ready(out)

    def call(k):
        nonlocal out
        out = compiled(out[0], out[1], k)
        return out[2]

    mem = compiled.memory_analysis()
    row = _phase_totals(log, lambda n: n == name)
    row.update(
        wall_s=wall,
        programs=compiles.n,
        temp_bytes=int(mem.temp_size_in_bytes) if mem else None,
        run_s=_median_step(call, steps),
    )
    return row


def _time_tune(problem, optimizer, steps):
    """The step :func:`pendjax.tune.tune` runs: its program's compile phases and the median interval between steps."""
    from pendjax import count_compiles
    from pendjax.tune import tune

    # The first step compiles; in a process with several devices the second compiles the same program again
    # (its inputs are now the first step's outputs, laid over the devices); the last also runs the held-out
    # evaluation. Those three are left out of the run time.
    n = steps + 3
    stamps = []

    def callback(info):
        stamps.append(time.perf_counter())  # info.loss is a float: the step has finished

    with _Phases() as log, count_compiles() as compiles:
        t0 = time.perf_counter()
        tune(
            problem,
            optimizer,
            steps=n,
            eval_every=n,
            keep="last",
            step_control=None,
            callback=callback,
            progress=False,
        )
    train = [(name, secs) for name, secs in zip(compiles.names, compiles.durations) if "train_step" in name]
    if not train:
        raise RuntimeError(f"no training program among {compiles.names}")
    row = _phase_totals(log, lambda name: name == _bare(train[0][0]))
    first = 0.0  # trace, lower and compile of the first of them alone
    for name, phase, secs in log:
        if _bare(name) == _bare(train[0][0]):
            first += secs
            if phase == "xla_s":
                break
    row.update(
        program=train[0][0],
        first_compile_s=first,
        training_compiles=len(train),
        training_xla_s_each=[secs for _, secs in train],
        first_step_wall_s=stamps[0] - t0,
        programs=compiles.n,
        program_names=list(compiles.names),
        all_programs_xla_s=compiles.seconds,
        run_s=float(np.median(np.diff(stamps[1 : steps + 2]))),
    )
    return row


def _k_problem(problem, K0):
    """The same problem with the gain trained directly: a FunctionFamily of a StateFeedback with the LQR family's limit."""
    import pendjax as pj
    from pendjax.tune import FunctionFamily

    limit = problem.family.limit
    family = FunctionFamily(lambda K: pj.StateFeedback(K=K, saturation=limit), name="gain")
    return dataclasses.replace(problem, family=family, start=jnp.asarray(K0)[None, :])


def _hlo_lines(fn, *args) -> int:
    return len(fn.lower(*args).as_text().splitlines())


def compare(batch: int, steps: int, horizon: float) -> dict:
    """Compile and run seconds of a step: tune()'s, with K trained, the hand-written one and the plain one."""
    import optax

    from pendjax.tune import DEFAULT_TUNE, TuneConfig, step_gradient

    cfg = TuneConfig.from_dict(dict(DEFAULT_TUNE, batch=batch, horizon=horizon))
    problem, optimizer = cfg.problem(), cfg.optimizer()
    opt = optax.chain(optax.clip_by_global_norm(cfg.clip_norm), optax.adam(cfg.lr))
    plain_step, plain_grad, K0 = _plain(cfg, problem, opt)
    hand_step, hand_loss = _hand_step(problem, opt, batch, True)
    params = problem.family.init(**cfg.init)
    k_problem = _k_problem(problem, K0)

    plain_ckpt = _plain(cfg, problem, opt, checkpoint=True)[0]
    rows = {"plain jit(vmap(scan)) step": _time_jit(plain_step, (K0, opt.init(K0), 0), steps, "plain_step")}
    rows["plain, jax.checkpoint on the step"] = _time_jit(
        plain_ckpt, (K0, opt.init(K0), 0), steps, "plain_step_checkpointed"
    )
    rows["pendjax tune() step"] = _time_tune(problem, optimizer, steps)
    rows["pendjax tune() step, K trained"] = _time_tune(k_problem, optimizer, steps)
    rows["hand-written jit step (public rollouts)"] = _time_jit(hand_step, (params, opt.init(params), 0), steps, "step")
    plain = rows["plain jit(vmap(scan)) step"]
    for r in rows.values():
        r["compile_ratio"] = r["compile_s"] / plain["compile_s"]
        if "first_compile_s" in r:
            r["first_compile_ratio"] = r["first_compile_s"] / plain["compile_s"]
        r["xla_ratio"] = r["xla_s"] / plain["xla_s"]
        r["run_ratio"] = r["run_s"] / plain["run_s"]

    # Program sizes (lowered StableHLO lines) of the loss and gradient each step computes; lowering compiles nothing.
    x0 = jnp.zeros((batch, 4))
    hlo = {
        "plain loss+grad": _hlo_lines(plain_grad, K0),
        "pendjax step_gradient (tune()'s loss+grad)": _hlo_lines(
            jax.jit(lambda p: step_gradient(problem, 0, p)), problem.start
        ),
        "pendjax step_gradient, K trained": _hlo_lines(
            jax.jit(lambda p: step_gradient(k_problem, 0, p)), k_problem.start
        ),
        "hand-written loss+grad (public rollouts)": _hlo_lines(
            jax.jit(lambda p: jax.value_and_grad(hand_loss)(p, x0)), params
        ),
        "LQR gain from the weights (family.build), forward": _hlo_lines(
            jax.jit(lambda p: problem.family.build(p, smooth=True).K), params
        ),
    }
    return {"batch": batch, "horizon_s": horizon, "dt_s": cfg.dt, "timed_steps": steps, "rows": rows, "hlo": hlo}


def _print_compare(res):
    print(
        f"\nstep of the main job's problem, batch {res['batch']}, {res['horizon_s']:g} s at {res['dt_s'] * 1e3:g} ms "
        f"(compile: JAX's trace + lower + XLA events of the step's program; run: median of {res['timed_steps']} "
        "steps; ratios to the plain step):"
    )
    print(f"{'step':<42} {'trace':>6} {'lower':>6} {'XLA':>6} {'compile':>8} {'ratio':>6} {'run s':>7} {'ratio':>6}")
    for name, r in res["rows"].items():
        print(
            f"{name:<42} {r['trace_s']:>6.2f} {r['lower_s']:>6.2f} {r['xla_s']:>6.2f} {r['compile_s']:>8.2f} "
            f"{r['compile_ratio']:>6.2f} {r['run_s']:>7.3f} {r['run_ratio']:>6.2f}"
        )
    tune_row = res["rows"]["pendjax tune() step"]
    print(
        f"(tune(): training program {tune_row['program']!r}, compiled {tune_row['training_compiles']}× (XLA s: "
        + ", ".join(f"{x:.1f}" for x in tune_row["training_xla_s_each"])
        + f"; the compile column is their sum, the first alone {tune_row['first_compile_s']:.1f} s, "
        f"{tune_row['first_compile_ratio']:.2f}× the plain step); {tune_row['programs']} programs compiled in the run, "
        f"{tune_row['all_programs_xla_s']:.1f} s of XLA; first step {tune_row['first_step_wall_s']:.1f} s after the call)"
    )
    print("lowered StableHLO lines:")
    for name, n in res["hlo"].items():
        print(f"  {name:<52} {n:>7}")


def main(argv: Sequence[str] | None = None) -> dict:
    from pendjax import storage as io

    p = argparse.ArgumentParser(prog="pendjax bench tune", description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("results") / "bench_tune.json")
    p.add_argument("--batch", type=int, default=1024)
    p.add_argument("--steps", type=int, default=5, help="optimiser steps to time (default 5)")
    p.add_argument("--horizon", type=float, default=2.0)
    p.add_argument(
        "--compile",
        action="store_true",
        help="only the compile comparison of issue 26 (tune()'s step, the hand-written and the plain step) and the "
        "checkpointed hand-written row; no row without checkpointing",
    )
    args = p.parse_args(argv)
    jax.config.update("jax_enable_x64", True)
    jax.config.update("jax_enable_compilation_cache", False)  # compile figures, not cache loads
    # The comparison first: the hand-written steps below reuse the rollouts' traces it leaves in JAX's caches.
    cmp = compare(args.batch, args.steps, args.horizon)
    hand = cmp["rows"]["hand-written jit step (public rollouts)"]
    res = run(args.batch, args.steps, args.horizon, checkpoints=() if args.compile else (False,))
    res["rows"] = {
        "checkpoint": {
            "compile_s": hand["wall_s"],
            "step_s_median": hand["run_s"],
            "steps_per_s": 1.0 / hand["run_s"],
            "implied_300_steps_s": 300 * hand["run_s"],
            "temp_bytes": hand["temp_bytes"],
            "timed_steps": args.steps,
        },
        **res["rows"],
    }
    for name, r in res["rows"].items():
        mb = r["temp_bytes"] / 2**20 if r["temp_bytes"] is not None else float("nan")
        print(
            f"{name:>14}: compile {r['compile_s']:.1f} s, step {r['step_s_median']:.3f} s (median of "
            f"{r['timed_steps']}), {r['steps_per_s']:.2f} steps/s, 300 steps ≈ {r['implied_300_steps_s']:.0f} s "
            f"(implied), temporaries {mb:.0f} MB"
        )
    _print_compare(cmp)
    res["compile"] = cmp["rows"]
    res["hlo_lines"] = cmp["hlo"]
    io.save_json(args.out, {"benchmark": "tune", **res, "metadata": io.run_metadata()})
    print(f"wrote {args.out}")
    return res


if __name__ == "__main__":
    main(sys.argv[1:])
