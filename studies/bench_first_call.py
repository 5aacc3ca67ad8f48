"""First-call benchmark: a user's first eager ``lqr``, ``place``, ``linearize`` and ``simulate`` in a fresh process.

Each measurement starts a fresh Python process (``sys.executable -c ...``)
that imports pendjax (x64 on, as the studies and tests run), builds the
inputs without touching JAX, then times the first call and a second,
identical call (``jax.block_until_ready`` on the result): wall time, and
the process's CPU time beside it (the machine may be shared; CPU time is
less sensitive to that). Calls:

* ``lqr``: ``pendjax.design.lqr(A, B, Q, R)`` on the 000 cart-rod's
  linearisation (``A, B`` from its closed-form ``linear_model()``, made in
  the parent process and passed as numbers), ``Q = diag(1, 50, 1, 1)``,
  ``R = 1``;
* ``place``: ``pendjax.design.place(A, B, poles)`` with the 000 document's
  poles at -10 spread by 0.002;
* ``linearize``: ``pendjax.linearize(cartpole_000())``;
* ``simulate``: 2 s at dt = 1 ms, RK4, of the 000 cart-rod from 0.1 rad under
  the LQR state feedback above saturated at 0.45 N;
* the python-control references ``control.lqr`` and ``control.place`` on the
  same matrices.

Each is run in ``--repeats`` fresh processes with the persistent compilation
cache off (medians reported), then with it on
(:func:`pendjax.enable_compilation_cache` on a temporary folder): one
process fills the cache and a second one, measured, starts from it (the
"second process" figure). Writes JSON (default
``results/bench_first_call.json``) and prints a table; with ``--before`` (by
default ``results/bench_first_call_before.json`` when it exists) it prints
the earlier figures beside the new ones. ``--root`` imports pendjax from
another checkout (how the "before" figures of a change are measured).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

#: The functions timed, in the order of the table.
CASES = ("lqr", "place", "linearize", "simulate", "control.lqr", "control.place")

U_MAX = 0.45
POLES = [-10.0, -10.002, -10.004, -10.006]
Q_DIAG = [1.0, 50.0, 1.0, 1.0]

# The child: setup (not timed) builds numpy inputs only, so the first timed call pays for everything JAX does
# on a first use (backend start-up included), as a user's first call does.
_CHILD = r"""
import json, os, sys, time
root, case, cache_dir = sys.argv[1:4]
min_compile, spec = float(sys.argv[4]), json.loads(sys.argv[5])
if root:
    sys.path.insert(0, root)
t0 = time.perf_counter()
import numpy as np
if case.startswith("control."):
    import control
    block = lambda r: r
else:
    import jax
    jax.config.update("jax_enable_x64", True)
    import pendjax as pj
    import pendjax.design  # imported on first use otherwise: part of the import here, not of the first call
    from pendjax.plants import cartpole_000
    if cache_dir:
        pj.enable_compilation_cache(cache_dir, min_compile_seconds=min_compile)
    block = jax.block_until_ready
import_s = time.perf_counter() - t0

A, B = np.array(spec["A"]), np.array(spec["B"])
Q, R, poles = np.diag(spec["q_diag"]), np.eye(1), np.array(spec["poles"])
if case in ("lqr", "control.lqr"):
    fn = (lambda: pj.design.lqr(A, B, Q, R)) if case == "lqr" else (lambda: control.lqr(A, B, Q, R))
elif case in ("place", "control.place"):
    fn = (lambda: pj.design.place(A, B, poles)) if case == "place" else (lambda: control.place(A, B, poles))
elif case == "linearize":
    plant = cartpole_000()
    fn = lambda: pj.linearize(plant)
elif case == "simulate":
    plant = cartpole_000()
    clip = getattr(pj.actuators, "Clip", pj.Saturation)  # a checkout from before Clip (--root): Saturation(u_max)
    controller = pj.StateFeedback(K=np.array(spec["gain"]), saturation=clip(spec["u_max"]))
    x0 = np.array([0.0, 0.1, 0.0, 0.0])
    fn = lambda: pj.simulate(plant, controller, x0, duration=2.0, dt=1e-3, method="rk4")
else:
    raise SystemExit(f"unknown case {case!r}")
out = {"import_s": import_s}
for name in ("first", "second"):
    c, w = time.process_time(), time.perf_counter()
    block(fn())
    out[name + "_s"], out[name + "_cpu_s"] = time.perf_counter() - w, time.process_time() - c
print("RESULT " + json.dumps(out))
"""


def _child_env() -> dict:
    """The environment without anything that would switch a compilation cache on behind our back."""
    env = {
        k: v
        for k, v in os.environ.items()
        if k not in ("JAX_COMPILATION_CACHE_DIR", "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS")
    }
    env["PENDJAX_COMPILATION_CACHE"] = "0"
    return env


def run_child(
    case: str,
    model: dict,
    root: str = "",
    cache_dir: str = "",
    min_compile_seconds: float = 0.5,
    timeout: float = 600.0,
) -> dict:
    """One fresh process timing ``case`` on ``model`` (:func:`model`):
    ``{"import_s", "first_s", "first_cpu_s", "second_s", "second_cpu_s"}``."""
    with tempfile.TemporaryDirectory() as cwd:  # not the repository: its pendjax/ would shadow --root
        spec = dict(q_diag=Q_DIAG, poles=POLES, u_max=U_MAX, **model)
        res = subprocess.run(
            [sys.executable, "-c", _CHILD, root, case, cache_dir, str(min_compile_seconds), json.dumps(spec)],
            capture_output=True,
            text=True,
            cwd=cwd,
            env=_child_env(),
            timeout=timeout,
        )
    lines = [line for line in res.stdout.splitlines() if line.startswith("RESULT ")]
    if res.returncode != 0 or not lines:
        raise RuntimeError(
            f"bench_first_call: the {case} process failed (exit {res.returncode}):\n{res.stderr[-3000:]}"
        )
    return json.loads(lines[-1][len("RESULT ") :])


def model() -> dict:
    """The inputs, made here once: the 000 cart-rod's ``A``, ``B`` (closed form) and the simulated loop's LQR
    gain (python-control), as lists for the children."""
    import control
    import numpy as np

    from pendjax.plants import cartpole_000

    A, B = cartpole_000().linear_model()
    K = control.lqr(A, B, np.diag(Q_DIAG), np.eye(1))[0]
    return {"A": np.asarray(A).tolist(), "B": np.asarray(B).tolist(), "gain": np.asarray(K).tolist()}


def _median(runs, key):
    return float(statistics.median(r[key] for r in runs))


def measure(
    cases: Sequence[str] = CASES,
    repeats: int = 3,
    root: str = "",
    cached: bool = True,
    min_compile_seconds: float = 0.5,
    progress: Callable[[str], object] | None = print,
) -> list[dict[str, Any]]:
    """For each case: medians over ``repeats`` fresh processes without a cache, and (``cached``) over as many
    pairs of processes sharing a fresh cache folder, the second of each pair measured."""
    inputs = model()
    rows = []
    for case in cases:
        cold = [run_child(case, inputs, root) for _ in range(repeats)]
        row = {"function": case, "repeats": repeats, "runs": cold}
        for key in ("import_s", "first_s", "first_cpu_s", "second_s", "second_cpu_s"):
            row[key] = _median(cold, key)
        if cached and not case.startswith("control."):
            warm = []
            for _ in range(repeats):
                with tempfile.TemporaryDirectory() as cache:
                    run_child(case, inputs, root, cache, min_compile_seconds)  # fills the cache
                    warm.append(run_child(case, inputs, root, cache, min_compile_seconds))
            row["cached_runs"] = warm
            for key in ("first_s", "first_cpu_s", "second_s"):
                row["cached_" + key] = _median(warm, key)
        rows.append(row)
        if progress:
            progress(
                f"  {case:14s} first {row['first_s']:.3f} s"
                + (f", second process with the cache {row['cached_first_s']:.3f} s" if "cached_first_s" in row else "")
            )
    return rows


def _fmt(v, width=8):
    return f"{v:{width}.3f}" if isinstance(v, (int, float)) else " " * (width - 1) + "-"


def table(rows: Sequence[dict[str, Any]], before: Sequence[dict[str, Any]] | None = None) -> str:
    """The figures as a text table, with the ``before`` rows (same format) beside them where given."""
    old = {r["function"]: r for r in (before or [])}
    head = f"{'function':14s} {'first':>8s} {'cpu':>8s} {'second':>8s} {'cached':>8s}"
    if before:
        head += f" | {'before':>8s} {'cpu':>8s} {'cached':>8s} {'speed-up':>8s}"
    lines = [head + "   (s; first call in a fresh process, cached: first call in a second process)"]
    for r in rows:
        line = (
            f"{r['function']:14s} {_fmt(r['first_s'])} {_fmt(r['first_cpu_s'])} {_fmt(r['second_s'])} "
            f"{_fmt(r.get('cached_first_s'))}"
        )
        if before:
            b = old.get(r["function"], {})
            speed = b["first_s"] / r["first_s"] if b.get("first_s") and r["first_s"] > 0 else None
            line += f" | {_fmt(b.get('first_s'))} {_fmt(b.get('first_cpu_s'))} {_fmt(b.get('cached_first_s'))} " + (
                f"{speed:7.1f}x" if speed else "       -"
            )
        lines.append(line)
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    from pendjax import storage as io

    p = argparse.ArgumentParser(prog="pendjax bench first-call", description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("results") / "bench_first_call.json")
    p.add_argument("--repeats", type=int, default=3, help="fresh processes per figure (medians; default 3)")
    p.add_argument("--cases", nargs="+", choices=CASES, default=list(CASES))
    p.add_argument("--no-cache", action="store_true", help="skip the second-process figures with the disk cache")
    p.add_argument(
        "--min-compile-seconds",
        type=float,
        default=0.5,
        help="enable_compilation_cache's threshold for the cached runs (default: its own, 0.5 s)",
    )
    p.add_argument(
        "--root",
        type=Path,
        default=None,
        help="import pendjax from this checkout instead (its folder holding pendjax/)",
    )
    p.add_argument(
        "--before",
        type=Path,
        default=None,
        help="earlier JSON of this benchmark to print beside (default: results/bench_first_call_before.json "
        "if it exists)",
    )
    args = p.parse_args(argv)
    if args.repeats < 1:
        p.error("--repeats must be at least 1")
    if args.root is not None and not (args.root / "pendjax" / "__init__.py").is_file():
        p.error(f"--root {args.root}: no pendjax/__init__.py there")
    before_path = args.before
    if before_path is None:
        default = Path("results") / "bench_first_call_before.json"
        before_path = default if default.is_file() and default.resolve() != args.out.resolve() else None
    before = None
    if before_path is not None:
        try:
            before = json.loads(Path(before_path).read_text())["rows"]
        except (OSError, ValueError, KeyError) as e:
            p.error(f"--before {before_path}: not a bench_first_call result ({e})")

    load = os.getloadavg() if hasattr(os, "getloadavg") else None
    t0 = time.perf_counter()
    print(f"first calls in fresh processes ({args.repeats} each), load average {load}:")
    rows = measure(
        args.cases,
        args.repeats,
        str(args.root.resolve()) if args.root else "",
        not args.no_cache,
        args.min_compile_seconds,
    )
    res = {
        "benchmark": "first_call",
        "rows": rows,
        "repeats": args.repeats,
        "min_compile_seconds": args.min_compile_seconds,
        "root": str(args.root) if args.root else None,
        "loadavg_start": load,
        "loadavg_end": os.getloadavg() if hasattr(os, "getloadavg") else None,
        "wall_s": time.perf_counter() - t0,
        "cpu_count": os.cpu_count(),
        "metadata": io.run_metadata(),
    }
    print(table(rows, before))
    io.save_json(args.out, res)
    print(f"wrote {args.out}")
    return res


if __name__ == "__main__":
    main(sys.argv[1:])
