"""The ``pendjax`` command.

``pendjax info``                      versions, devices, x64 state
``pendjax study list``                the studies
``pendjax study run NAME [...]``      run a study (``--quick``, ``--out DIR``)
``pendjax bench [rollout|design|tune|basin|smooth] [...]``  benchmarks (JSON + table)
``pendjax tune [--config F.toml] [...]``   a tuning study: tuned vs classical, JSON + table + figures
``pendjax tune --resume DIR``               continue an interrupted run
``pendjax tune --diagnose [...]``           the gradient's health at the start, instead of tuning
``pendjax robust basin|montecarlo|margins|sampling``  robustness at scale, JSON + PNG
``pendjax animate FILE.npz [...] --out X.gif``  saved trajectories side by side as a GIF
"""

from __future__ import annotations

import argparse
import os
import sys


def _use_all_cores() -> None:
    """Show XLA one CPU device per core (before its backend starts), so batched rollouts shard over them.

    XLA's CPU backend runs one program on one device; a batch split over N
    host devices runs on N cores (``docs/benchmarks.md``: 1.3-1.6× on 2
    cores). Skipped if ``XLA_FLAGS`` already sets a device count, and
    switched off with ``PENDJAX_HOST_DEVICES=1`` (or set to another count).
    """
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_force_host_platform_device_count" in flags:
        return
    try:  # too late once XLA has started (main() called from a running program): leave it alone
        from jax._src import xla_bridge

        if xla_bridge.backends_are_initialized():
            return
    except (ImportError, AttributeError):
        return
    requested = os.environ.get("PENDJAX_HOST_DEVICES")
    try:
        n = int(requested) if requested else len(os.sched_getaffinity(0))
    except (ValueError, AttributeError):
        n = os.cpu_count() or 1
    if n > 1:
        os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={n}".strip()


def _info(args) -> int:
    import jax

    if args.x64:
        jax.config.update("jax_enable_x64", True)
    from .storage import run_metadata

    for key, value in run_metadata().items():
        print(f"{key:>10}: {value}")
    return 0


def _study(args, rest) -> int:
    from .studies import STUDIES, load

    if args.action == "list":
        for name, (_, description) in STUDIES.items():
            print(f"{name:<18} {description}")
        return 0
    if not args.name:
        print("pendjax study run: give a study name (pendjax study list)", file=sys.stderr)
        return 2
    try:
        module = load(args.name)
    except ValueError as e:
        print(f"pendjax study run: {e}", file=sys.stderr)
        return 2
    module.main(rest)
    return 0


def _bench(rest) -> int:
    from .studies import bench_basin, bench_design, bench_rollout, bench_smooth, bench_tune

    benches = {"rollout": bench_rollout, "design": bench_design, "tune": bench_tune, "basin": bench_basin,
               "smooth": bench_smooth}
    which = rest[0] if rest and rest[0] in benches else "rollout"
    if rest and rest[0] in benches:
        rest = rest[1:]
    benches[which].main(rest)
    return 0


#: The default study of ``pendjax tune``: 000 cart-rod, θ0 uniform in ±30°, 0.45 N hard limit;
#: LQR weights tuned from Q = I, R = 1, compared with the document's best fixed poles (-10).
DEFAULT_TUNE = {
    "plant": "000", "family": "lqr", "init": {"Q_diag": [1.0, 1.0, 1.0, 1.0], "R_diag": [1.0]},
    "reference": {"family": "poles", "init": {"poles": [-10.0, -10.002, -10.004, -10.006]},
                  "label": "document poles at -10"},
}


def _tune(rest) -> int:
    import json
    from pathlib import Path

    import jax

    jax.config.update("jax_enable_x64", True)
    from .tune import CheckpointError, ConfigError, TuneConfig, load_config, tune
    from .tune.engine import read_checkpoint_meta
    from .tune.report import write_report

    p = argparse.ArgumentParser(prog="pendjax tune", description="tune a controller family by gradient descent and "
                                "compare it with the classical design on held-out states under hard limits")
    p.add_argument("--config", type=Path, help="TOML file with TuneConfig keys (default: the 000 LQR study); "
                   "plant and family may name factories 'package.module:function'")
    p.add_argument("--out", type=Path, default=Path("results") / "tune", help="run folder (default results/tune)")
    p.add_argument("--resume", type=Path, metavar="DIR", help="continue the run in DIR with its stored config")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key (VALUE as JSON, e.g. --set steps=50 --set family='\"poles\"')")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--diagnose", action="store_true",
                   help="measure the gradient's health at the starting parameters instead of tuning "
                        "(finite differences, SNR across draws, horizon and sharpness sweeps); writes "
                        "diagnosis.json, diagnosis.md and diagnosis.png to --out")
    p.add_argument("--draws", type=int, default=8, help="batch draws for --diagnose (default 8)")
    p.add_argument("--horizons", default=None, metavar="T1,T2,...",
                   help="horizons [s] for --diagnose (default: 10, 25, 50, 75 and 100 %% of the config's)")
    p.add_argument("--sharpness", default=None, metavar="S1,S2,...",
                   help="surrogate sharpness values for --diagnose ('' for none; default: ×¼ … ×4 the config's)")
    args = p.parse_args(rest)
    if args.diagnose and args.resume:
        print("pendjax tune: --diagnose and --resume do not go together", file=sys.stderr)
        return 2
    try:
        if args.resume:
            if args.config is not None or args.set:
                raise ConfigError("--resume continues a run with its stored config; --config and --set cannot "
                                  "change it (start a new run with --out instead)")
            out = args.resume
            stored = read_checkpoint_meta(out / "checkpoint.npz").get("identity", {}).get("config")
            if stored is None:
                raise CheckpointError(f"{out}: this run was started from Python with a Problem, not a config; "
                                      "resume it there with tune(problem, ..., out=..., resume=True)")
            config = TuneConfig.from_dict(stored)
        else:
            out = args.out
            raw = dict(DEFAULT_TUNE) if args.config is None else load_config(args.config).to_dict()
            for item in args.set:
                key, sep, value = item.partition("=")
                if not sep:
                    raise ConfigError(f"--set {item!r}: expected KEY=VALUE")
                try:
                    raw[key] = json.loads(value)
                except json.JSONDecodeError:
                    raw[key] = value
            config = TuneConfig.from_dict(raw)
        if args.diagnose:
            return _diagnose(config, out, args.draws, _floats(args.horizons, "--horizons"),
                             _floats(args.sharpness, "--sharpness"))
        result = tune(config, out=out, resume=bool(args.resume), progress=not args.no_progress)
    except (ConfigError, CheckpointError) as e:
        print(f"pendjax tune: {e}", file=sys.stderr)
        return 2
    report = write_report(result, out)
    print(report["text"])
    print(f"wrote {out}/summary.json, table.md, loss.png, trajectories.png")
    return 0


def _floats(text, flag):
    """``"0.5,1"`` -> ``[0.5, 1.0]``; ``None`` stays ``None``; ``""`` is an empty list."""
    from .tune import ConfigError

    if text is None:
        return None
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise ConfigError(f"{flag}: expected comma-separated numbers, got {text!r}") from None
    if any(not v > 0 for v in values):
        raise ConfigError(f"{flag}: values must be positive, got {text!r}")
    return values


def _diagnose(config, out, draws, horizons=None, sharpness=None) -> int:
    from . import plots, storage
    from .tune import diagnose

    if draws < 2:
        print("pendjax tune: --draws must be at least 2", file=sys.stderr)
        return 2
    problem = config.problem()
    d = diagnose(problem, draws=draws, horizons=horizons, sharpness=sharpness)
    storage.save_json(out / "diagnosis.json", {"config": config.to_dict(), **d.to_dict(),
                                               "metadata": storage.run_metadata()})
    storage.save_text(out / "diagnosis.md", d.text())
    plots.save_figure(plots.plot_diagnosis(d, title=f"gradient health: {problem.describe()}"), out / "diagnosis.png")
    print(d.text())
    print(f"wrote {out}/diagnosis.json, diagnosis.md, diagnosis.png")
    return 0


def _robust(rest) -> int:
    from pathlib import Path

    import jax

    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp
    import numpy as np

    from . import plots, robust, storage
    from .controllers import presets
    from .plants import cartpole_000

    p = argparse.ArgumentParser(prog="pendjax robust", description="robustness of the 000 pole-placement design "
                                "(0.45 N) at scale; margins runs the robustness study")
    p.add_argument("what", choices=["basin", "montecarlo", "margins", "sampling"])
    p.add_argument("--pole", type=float, default=-10.0, help="000 design: all poles at this value")
    p.add_argument("--resolution", type=int, default=128, help="basin grid per axis")
    p.add_argument("--n", type=int, default=10_000, help="Monte Carlo draws")
    p.add_argument("--spread", action="append", default=[], metavar="FIELD=S",
                   help="relative spread of a plant field (default m=0.3 and l=0.3)")
    p.add_argument("--theta0-deg", type=float, default=30.0)
    p.add_argument("--duration", type=float, default=3.0)
    p.add_argument("--chunk-size", type=int, default=16_384)
    p.add_argument("--shard", action="store_true", help="spread each chunk over all local devices")
    p.add_argument("--out", type=Path, default=Path("results") / "robust")
    args, extra = p.parse_known_args(rest)
    if args.what == "margins":
        from .studies import robustness

        robustness.main(["--out", str(args.out)] + extra)
        return 0
    kw = dict(duration=args.duration, chunk_size=args.chunk_size, shard=args.shard, progress=True)
    plant, ctrl = cartpole_000(), presets.pole_placement_000(args.pole)
    if args.what == "basin":
        res = robust.basin(plant, ctrl, theta_range=(-1.2, 1.2), theta_dot_range=(-10, 10),
                           resolution=args.resolution, **kw)
        storage.save_json(args.out / "basin.json", {"theta": res.theta, "theta_dot": res.theta_dot,
                                               "success": res.success, "area_fraction": res.area_fraction,
                                               "area": res.area, "pole": args.pole, "metadata": storage.run_metadata()})
        plots.save_figure(plots.plot_basin(res, title=f"000, poles at {args.pole:g}, |F| ≤ 0.45 N"),
                          args.out / "basin.png")
        print(f"basin: {100 * res.area_fraction:.1f}% of the grid, area {res.area:.3g} rad²/s; wrote {args.out}")
    elif args.what == "montecarlo":
        spreads = {k: float(v) for k, v in (s.split("=") for s in args.spread)} or {"m": 0.3, "l": 0.3}
        x0 = jnp.array([0.0, np.deg2rad(args.theta0_deg), 0.0, 0.0])
        mc = robust.monte_carlo(plant, ctrl, x0, spreads=spreads, n=args.n, **kw)
        storage.save_json(args.out / "montecarlo.json", {"spreads": spreads, **mc.summary(), "metadata": storage.run_metadata()})
        plots.save_figure(plots.plot_outcome_histogram(mc.outcome.itae, mc.outcome.success,
                                                       title=f"000 poles at {args.pole:g}, θ0 = {args.theta0_deg:g}°, "
                                                             f"spreads {spreads}: {100 * mc.success_rate:.1f}% recover"),
                          args.out / "montecarlo.png")
        print(f"Monte Carlo over {args.n} plants ({spreads}): success {100 * mc.success_rate:.1f}%, "
              f"ITAE quantiles {mc.itae_quantiles}; worst: {mc.worst[0]}; wrote {args.out}")
    else:
        plant3 = __import__("pendjax.plants", fromlist=["cartpole_003"]).cartpole_003()
        periods = [0.1, 0.05, 0.02, 0.01, 0.005]
        res = robust.sampling_sweep(plant3, lambda T0: presets.predictive_003(period=T0, horizon=10), periods,
                                    jnp.array([[0.0, 0.05, 0.0, 0.0]]), duration=args.duration)
        storage.save_json(args.out / "sampling.json", {"periods": res, "metadata": storage.run_metadata()})
        fig = plots._figure(1, 1, (5.5, 3.4))[0]
        ax = fig.axes[0]
        ax.semilogx(list(res), [r["success_rate"] for r in res.values()], "o-")
        ax.set_xlabel("sampling period T0 [s]")
        ax.set_ylabel("holds upright (1) / falls (0)")
        ax.set_title("003 predictive control, N = 10, λ = 0.1", fontsize=10)
        ax.grid(True, alpha=0.3)
        plots.save_figure(fig, args.out / "sampling.png")
        for T0, r in res.items():
            print(f"T0 = {T0:g} s: {'holds' if r['success_rate'] == 1 else 'falls'}")
    return 0


def _animate(rest) -> int:
    from pathlib import Path

    p = argparse.ArgumentParser(prog="pendjax animate", description="render saved trajectories (.npz, written by "
                                "pendjax.animation.save_trajectory or any study) side by side as an animated GIF")
    p.add_argument("files", nargs="+", type=Path, help="trajectory files, one panel each")
    p.add_argument("--out", type=Path, default=Path("animation.gif"), help="output GIF (default animation.gif)")
    p.add_argument("--fps", type=int, default=15)
    p.add_argument("--speed", type=float, default=1.0, help="playback speed, 2 = twice real time")
    p.add_argument("--duration", type=float, help="simulated seconds to show (default: the longest)")
    p.add_argument("--title", default=None)
    p.add_argument("--input-label", default="u", help="name and unit of the input, e.g. 'F [N]'")
    args = p.parse_args(rest)
    from .animation import animate, load_trajectory

    try:
        loaded = [load_trajectory(f) for f in args.files]
        labels = [label or f.stem for (_, _, label), f in zip(loaded, args.files)]
        path = animate([t for t, _, _ in loaded], [pl for _, pl, _ in loaded], labels, args.out, fps=args.fps,
                       speed=args.speed, duration=args.duration, title=args.title, input_label=args.input_label)
    except ValueError as e:
        print(f"pendjax animate: {e}", file=sys.stderr)
        return 2
    print(f"wrote {path}")
    return 0


def main(argv=None) -> int:
    _use_all_cores()
    from .compilation_cache import enable_compilation_cache

    enable_compilation_cache()  # PENDJAX_COMPILATION_CACHE=0 opts out
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(prog="pendjax", description="JAX workbench for differentiable tuning of pendulum controllers",
                                     epilog="Compiled programs are kept in JAX's persistent cache (~/.cache/pendjax/jax) "
                                     "so a repeated run starts faster; PENDJAX_COMPILATION_CACHE=0 opts out, "
                                     "PENDJAX_COMPILATION_CACHE=DIR moves it.")
    sub = parser.add_subparsers(dest="command", required=True)
    p_info = sub.add_parser("info", help="versions, devices and the x64 flag")
    p_info.add_argument("--x64", action="store_true", help="enable float64 before reporting")
    p_study = sub.add_parser("study", help="list or run the studies")
    p_study.add_argument("action", choices=["list", "run"])
    p_study.add_argument("name", nargs="?")
    sub.add_parser("bench", help="benchmarks: rollout (default), design, tune, basin or smooth; options: pendjax bench rollout --help",
                   add_help=False)
    sub.add_parser("tune", help="a tuning study (options: pendjax tune --help)", add_help=False)
    sub.add_parser("robust", help="robustness: basin, montecarlo, margins, sampling (pendjax robust --help)",
                   add_help=False)
    sub.add_parser("animate", help="render saved trajectories as a GIF (pendjax animate --help)", add_help=False)
    args, rest = parser.parse_known_args(argv)
    if args.command == "info":
        if rest:
            parser.error(f"unrecognised arguments: {' '.join(rest)}")
        return _info(args)
    if args.command == "study":
        return _study(args, rest)
    if args.command == "tune":
        return _tune(rest)
    if args.command == "robust":
        return _robust(rest)
    if args.command == "animate":
        return _animate(rest)
    return _bench([r for r in rest if r != "--"])


if __name__ == "__main__":
    sys.exit(main())
