"""Basin-map benchmark: a 512 × 512 grid of (θ, θ̇), 2 s at 1 ms with RK4, float64 and float32,
one device against the batch sharded over forced host devices.

Each configuration runs in its own process (the device count is fixed at
JAX start-up): wall time of the whole basin after a warm-up on a small grid
(same shapes per chunk, so the compiled program is reused), and rollouts
per second. JSON to ``results/bench_basin.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

_CHILD = r"""
import os, sys, time, json
import jax
jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp
from pendjax import robust
from pendjax.controllers import presets
from pendjax.plants import cartpole_000
res, dtype, shard, chunk = int(sys.argv[1]), sys.argv[2], sys.argv[3] == "1", int(sys.argv[4])
dt = jnp.float32 if dtype == "float32" else jnp.float64
kw = dict(theta_range=(-1.2, 1.2), theta_dot_range=(-10, 10), duration=2.0, chunk_size=chunk, shard=shard, dtype=dt)
plant, ctrl = cartpole_000(), presets.pole_placement_000(-10.0)
robust.basin(plant, ctrl, resolution=(chunk // 8, 8), **kw)  # compile the chunk program
t = time.perf_counter()
b = robust.basin(plant, ctrl, resolution=res, **kw)
wall = time.perf_counter() - t
print(json.dumps({"devices": len(jax.devices()), "dtype": dtype, "shard": shard, "wall_s": wall,
                  "rollouts_per_s": res * res / wall, "area_fraction": b.area_fraction}))
"""


def main(argv: Sequence[str] | None = None) -> list[dict[str, Any]]:
    from pendjax import storage as io

    p = argparse.ArgumentParser(prog="pendjax bench basin", description=__doc__.splitlines()[0])
    p.add_argument("--resolution", type=int, default=512)
    p.add_argument("--chunk-size", type=int, default=16_384)
    p.add_argument("--devices", type=int, default=2, help="forced host devices for the sharded runs")
    p.add_argument("--out", type=Path, default=Path("results") / "bench_basin.json")
    args = p.parse_args(argv)
    rows: list[dict[str, Any]] = []
    for dtype in ("float64", "float32"):
        for devices in (1, args.devices):
            env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
            if devices > 1:
                env["XLA_FLAGS"] = f"--xla_force_host_platform_device_count={devices}"
            out = subprocess.run(
                [
                    sys.executable,
                    "-c",
                    _CHILD,
                    str(args.resolution),
                    dtype,
                    "1" if devices > 1 else "0",
                    str(args.chunk_size),
                ],
                capture_output=True,
                text=True,
                env=env,
                check=True,
            )
            row = json.loads(out.stdout.strip().splitlines()[-1])
            rows.append(row)
            print(
                f"{dtype}  devices {row['devices']}  {args.resolution}x{args.resolution}: {row['wall_s']:.1f} s, "
                f"{row['rollouts_per_s']:.0f} rollouts/s, basin {100 * row['area_fraction']:.1f}%"
            )
    base = {r["dtype"]: r["wall_s"] for r in rows if r["devices"] == 1}
    for r in rows:
        r["speedup_vs_one_device"] = base[r["dtype"]] / r["wall_s"]
    io.save_json(
        args.out, {"benchmark": "basin", "resolution": args.resolution, "rows": rows, "metadata": io.run_metadata()}
    )
    print(f"wrote {args.out}")
    return rows


if __name__ == "__main__":
    main(sys.argv[1:])
