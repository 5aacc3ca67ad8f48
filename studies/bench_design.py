"""Synthesis benchmark: vmapped LQR over many weight sets, gradients of K, and large Lyapunov/Riccati solves.

* ``lqr`` vmapped over N diagonal weight sets (Q, R) on the 000 cart-rod,
  against a Python loop over ``control.lqr`` (timed on a subset and scaled);
* one gradient of a scalar function of K with respect to all of (Q, R) by the
  implicit function theorem, against central finite differences through
  ``control.lqr`` (2 solves per weight entry);
* Lyapunov, Stein, CARE and DARE solves at n = 200 (sign-function and
  doubling iterations, no n²×n² system) and their reverse-mode gradients,
  beside scipy's ``solve_continuous_lyapunov``, ``solve_discrete_lyapunov``,
  ``solve_continuous_are`` and ``solve_discrete_are`` in the same process;

medians over repeats, compilation timed separately; JSON to
``results/bench_design.json``.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np


def _median(fn, repeats):
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(fn())
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def run(n_weights: int, repeats: int, loop_sample: int) -> dict:
    import control

    import pendjax as pj
    from pendjax.design import lqr
    from pendjax.plants import cartpole_000

    A, B = (np.asarray(M) for M in pj.linearize(cartpole_000()))
    rng = np.random.default_rng(0)
    q = np.exp(rng.uniform(-2, 2, size=(n_weights, 4)))
    r = np.exp(rng.uniform(-2, 2, size=(n_weights,)))
    Qs, Rs = jax.vmap(jnp.diag)(jnp.asarray(q)), jnp.asarray(r)[:, None, None]
    batched = jax.jit(jax.vmap(lambda Q, R: lqr(A, B, Q, R).K))
    t0 = time.perf_counter()
    Ks = jax.block_until_ready(batched(Qs, Rs))
    compile_s = time.perf_counter() - t0
    t_vmap = _median(lambda: batched(Qs, Rs), repeats)
    idx = rng.choice(n_weights, size=loop_sample, replace=False)
    t0 = time.perf_counter()
    Kc = [control.lqr(A, B, np.diag(q[i]), np.array([[r[i]]]))[0] for i in idx]
    t_loop = (time.perf_counter() - t0) / loop_sample * n_weights
    max_rel = max(float(np.max(np.abs(Ks[i] - k)) / np.max(np.abs(k))) for i, k in zip(idx, Kc))

    # d/d(q, r) of sum(K) at one weight set.
    q0, r0 = q[0], r[0]
    f = jax.jit(jax.grad(lambda qq, rr: jnp.sum(lqr(A, B, jnp.diag(qq), rr[None, None]).K), argnums=(0, 1)))
    jax.block_until_ready(f(jnp.asarray(q0), jnp.asarray(r0)))
    t_grad = _median(lambda: f(jnp.asarray(q0), jnp.asarray(r0)), repeats)
    gq, gr = f(jnp.asarray(q0), jnp.asarray(r0))

    def fd():
        h, out = 1e-6, []
        for j in range(5):
            e = np.zeros(5)
            e[j] = h

            def k_sum(v):
                return np.sum(control.lqr(A, B, np.diag(v[:4]), np.array([[v[4]]]))[0])

            v0 = np.concatenate([q0, [r0]])
            out.append((k_sum(v0 + e) - k_sum(v0 - e)) / (2 * h))
        return np.array(out)

    t0 = time.perf_counter()
    g_fd = fd()
    t_fd = time.perf_counter() - t0
    g_ours = np.concatenate([np.asarray(gq), [float(gr)]])
    return {
        "n_weights": n_weights,
        "vmap_lqr_s": t_vmap,
        "vmap_compile_s": compile_s,
        "control_lqr_loop_s": t_loop,
        "loop_over_vmap": t_loop / t_vmap,
        "max_rel_diff_K_vs_control": max_rel,
        "grad_s": t_grad,
        "fd_through_control_s": t_fd,
        "fd_over_grad": t_fd / t_grad,
        "max_rel_diff_grad_vs_fd": float(np.max(np.abs(g_ours - g_fd)) / np.max(np.abs(g_fd))),
    }


def _large_problem(n, seed=0):
    """A random n-state problem with a few unstable modes, eight inputs, and a stable F for the Lyapunov solves."""
    import scipy.linalg as sl

    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n)) / np.sqrt(n) - 0.9 * np.eye(n)
    B = rng.normal(size=(n, 8))
    F = A - (np.max(np.linalg.eigvals(A).real) + 0.5) * np.eye(n)
    E = rng.normal(size=(n, n))
    E = E @ E.T / n
    dt = 0.05
    Ad = sl.expm(A * dt)
    Fd = sl.expm(F * dt)
    return dict(A=A, B=B * np.sqrt(dt), Bc=B, F=F, Fd=Fd, E=E, Ad=Ad, Q=np.eye(n), R=np.eye(8))


def run_large(n: int, repeats: int, solves: Sequence[str] = ("lyapunov", "stein", "care", "dare")) -> dict:
    """Lyapunov, Stein, CARE and DARE (those in ``solves``) at n states: pendjax (jit), its gradients, scipy."""
    import scipy.linalg as sl

    from pendjax.design import care_gain, dare_gain, lyapunov, stein

    pb = _large_problem(n)
    F, Fd, E, A, Ad, B, Bc, Q, R = (pb[k] for k in ("F", "Fd", "E", "A", "Ad", "B", "Bc", "Q", "R"))
    cases = {
        "lyapunov": (lambda F_, E_: lyapunov(F_, E_), (F, E), lambda: sl.solve_continuous_lyapunov(F.T, -E)),
        "stein": (lambda F_, E_: stein(F_, E_), (Fd, E), lambda: sl.solve_discrete_lyapunov(Fd.T, E)),
        "care": (lambda A_, Q_: care_gain(A_, Bc, Q_, R), (A, Q), lambda: sl.solve_continuous_are(A, Bc, Q, R)),
        "dare": (lambda A_, Q_: dare_gain(A_, B, Q_, R), (Ad, Q), lambda: sl.solve_discrete_are(Ad, B, Q, R)),
    }
    rows = []
    for name in solves:
        fn, args, oracle = cases[name]
        solve = jax.jit(lambda *a, fn=fn: jax.tree.leaves(fn(*a))[0])
        # The gradient of a scalar of the solution (and, for the Riccati ones, of the gain) in both arguments.
        grad = jax.jit(jax.grad(lambda *a, fn=fn: sum(jnp.sum(x**2) for x in jax.tree.leaves(fn(*a))), argnums=(0, 1)))
        t0 = time.perf_counter()
        X = np.asarray(jax.block_until_ready(solve(*args)))
        compile_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        jax.block_until_ready(grad(*args))
        grad_compile_s = time.perf_counter() - t0
        t_ours = _median(lambda: solve(*args), repeats)
        t_grad = _median(lambda: grad(*args), repeats)
        X_sp = oracle()
        t_sp = _median(oracle, repeats)
        rows.append(
            {
                "solve": name,
                "n": n,
                "pendjax_s": t_ours,
                "pendjax_grad_s": t_grad,
                "scipy_s": t_sp,
                "scipy_over_pendjax": t_sp / t_ours,
                "compile_s": compile_s,
                "grad_compile_s": grad_compile_s,
                "max_rel_diff_vs_scipy": float(np.max(np.abs(X - X_sp)) / np.max(np.abs(X_sp))),
            }
        )
    return {"n": n, "rows": rows}


def main(argv: Sequence[str] | None = None) -> dict:
    from pendjax import storage as io

    p = argparse.ArgumentParser(prog="pendjax bench design", description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("results") / "bench_design.json")
    p.add_argument("--quick", action="store_true")
    p.add_argument("--n-large", type=int, default=None, help="states of the large solves (default 200, quick 16)")
    args = p.parse_args(argv)
    jax.config.update("jax_enable_x64", True)
    res = run(500 if args.quick else 10_000, 2 if args.quick else 5, 50 if args.quick else 300)
    n_large = args.n_large if args.n_large is not None else (16 if args.quick else 200)
    # Quick (the smoke test) compiles two of the four: each solve and gradient is its own program.
    res["large"] = run_large(n_large, 2, ("lyapunov", "care")) if args.quick else run_large(n_large, 7)
    print(
        f"lqr over {res['n_weights']} weight sets: vmap {res['vmap_lqr_s']:.3f} s "
        f"(compile {res['vmap_compile_s']:.2f} s), control.lqr loop {res['control_lqr_loop_s']:.2f} s "
        f"-> {res['loop_over_vmap']:.0f}x; max rel. difference of K {res['max_rel_diff_K_vs_control']:.1e}"
    )
    print(
        f"gradient of sum(K) w.r.t. (Q, R): implicit {res['grad_s'] * 1e3:.2f} ms, central differences "
        f"through control.lqr {res['fd_through_control_s'] * 1e3:.1f} ms -> {res['fd_over_grad']:.0f}x; "
        f"max rel. difference {res['max_rel_diff_grad_vs_fd']:.1e}"
    )
    print(f"n = {n_large} (medians; jit, float64): solve, its reverse-mode gradient, scipy, scipy/pendjax, agreement")
    for r in res["large"]["rows"]:
        print(
            f"  {r['solve']:9s} {r['pendjax_s'] * 1e3:8.1f} ms  grad {r['pendjax_grad_s'] * 1e3:8.1f} ms  "
            f"scipy {r['scipy_s'] * 1e3:8.1f} ms  {r['scipy_over_pendjax']:5.2f}x  "
            f"rel. diff {r['max_rel_diff_vs_scipy']:.1e}"
            f"  (compile {r['compile_s']:.1f} s, gradient {r['grad_compile_s']:.1f} s)"
        )
    io.save_json(args.out, {"benchmark": "design", **res, "metadata": io.run_metadata()})
    print(f"wrote {args.out}")
    return res


if __name__ == "__main__":
    main(sys.argv[1:])
