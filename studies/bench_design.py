"""Synthesis benchmark: vmapped LQR over many weight sets, and gradients of K, against python-control.

* ``lqr`` vmapped over N diagonal weight sets (Q, R) on the 000 cart-rod,
  against a Python loop over ``control.lqr`` (timed on a subset and scaled);
* one gradient of a scalar function of K with respect to all of (Q, R) by the
  implicit function theorem, against central finite differences through
  ``control.lqr`` (2 solves per weight entry);

medians over repeats, compilation timed separately; JSON to
``results/bench_design.json``.
"""

from __future__ import annotations

import argparse
import sys
import time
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
        "vmap_lqr_s": t_vmap, "vmap_compile_s": compile_s,
        "control_lqr_loop_s": t_loop, "loop_over_vmap": t_loop / t_vmap,
        "max_rel_diff_K_vs_control": max_rel,
        "grad_s": t_grad, "fd_through_control_s": t_fd, "fd_over_grad": t_fd / t_grad,
        "max_rel_diff_grad_vs_fd": float(np.max(np.abs(g_ours - g_fd)) / np.max(np.abs(g_fd))),
    }


def main(argv=None):
    from pendjax import storage as io

    p = argparse.ArgumentParser(prog="pendjax bench design", description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("results") / "bench_design.json")
    p.add_argument("--quick", action="store_true")
    args = p.parse_args(argv)
    jax.config.update("jax_enable_x64", True)
    res = run(500 if args.quick else 10_000, 2 if args.quick else 5, 50 if args.quick else 300)
    print(f"lqr over {res['n_weights']} weight sets: vmap {res['vmap_lqr_s']:.3f} s "
          f"(compile {res['vmap_compile_s']:.2f} s), control.lqr loop {res['control_lqr_loop_s']:.2f} s "
          f"-> {res['loop_over_vmap']:.0f}x; max rel. difference of K {res['max_rel_diff_K_vs_control']:.1e}")
    print(f"gradient of sum(K) w.r.t. (Q, R): implicit {res['grad_s'] * 1e3:.2f} ms, central differences "
          f"through control.lqr {res['fd_through_control_s'] * 1e3:.1f} ms -> {res['fd_over_grad']:.0f}x; "
          f"max rel. difference {res['max_rel_diff_grad_vs_fd']:.1e}")
    io.save_json(args.out, {"benchmark": "design", **res, "metadata": io.run_metadata()})
    print(f"wrote {args.out}")
    return res


if __name__ == "__main__":
    main(sys.argv[1:])
