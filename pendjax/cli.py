"""The ``pendjax`` command.

``pendjax info``                      versions, devices, x64 state
``pendjax study list``                the studies
``pendjax study run NAME [...]``      run a study (``--quick``, ``--out DIR``)
``pendjax bench [rollout|design|tune] [...]``  benchmarks (JSON + table)
``pendjax tune [--config F.toml] [...]``   a tuning study: tuned vs classical, JSON + table + figures
``pendjax tune --resume DIR``               continue an interrupted run
"""

from __future__ import annotations

import argparse
import sys


def _info(args) -> int:
    import jax

    if args.x64:
        jax.config.update("jax_enable_x64", True)
    from .io import run_metadata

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
    from .studies import bench_design, bench_rollout, bench_tune

    benches = {"rollout": bench_rollout, "design": bench_design, "tune": bench_tune}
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
    from .tune.report import write_report

    p = argparse.ArgumentParser(prog="pendjax tune", description="tune a controller family by gradient descent and "
                                "compare it with the classical design on held-out states under hard limits")
    p.add_argument("--config", type=Path, help="TOML file with TuneConfig keys (default: the 000 LQR study)")
    p.add_argument("--out", type=Path, default=Path("results") / "tune", help="run folder (default results/tune)")
    p.add_argument("--resume", type=Path, metavar="DIR", help="continue the run in DIR with its stored config")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key (VALUE as JSON, e.g. --set steps=50 --set family='\"poles\"')")
    p.add_argument("--no-progress", action="store_true")
    args = p.parse_args(rest)
    try:
        if args.resume:
            from .io import load_json

            out = args.resume
            with np_load_meta(out / "checkpoint.npz") as meta:
                config = TuneConfig.from_dict(meta["config"])
        else:
            out = args.out
            raw = dict(DEFAULT_TUNE) if args.config is None else load_config(args.config).to_dict()
            for item in args.set:
                key, _, value = item.partition("=")
                try:
                    raw[key] = json.loads(value)
                except json.JSONDecodeError:
                    raw[key] = value
            config = TuneConfig.from_dict(raw)
        result = tune(config, out, resume=bool(args.resume), progress=not args.no_progress)
    except (ConfigError, CheckpointError) as e:
        print(f"pendjax tune: {e}", file=sys.stderr)
        return 2
    report = write_report(result, out)
    print(report["text"])
    print(f"wrote {out}/summary.json, table.md, loss.png, trajectories.png")
    return 0


class np_load_meta:
    """Read only the stored config of a checkpoint (clear errors for missing or corrupt files)."""

    def __init__(self, path):
        self.path = path

    def __enter__(self):
        import json

        import numpy as np

        from .tune import CheckpointError

        try:
            with np.load(self.path) as data:
                return json.loads(bytes(data["meta"]).decode())
        except FileNotFoundError:
            raise CheckpointError(f"{self.path}: no checkpoint to resume from") from None
        except Exception as e:
            raise CheckpointError(f"{self.path}: corrupt checkpoint ({type(e).__name__}: {e})") from None

    def __exit__(self, *exc):
        return False


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(prog="pendjax", description="JAX workbench for differentiable tuning of pendulum controllers")
    sub = parser.add_subparsers(dest="command", required=True)
    p_info = sub.add_parser("info", help="versions, devices and the x64 flag")
    p_info.add_argument("--x64", action="store_true", help="enable float64 before reporting")
    p_study = sub.add_parser("study", help="list or run the studies")
    p_study.add_argument("action", choices=["list", "run"])
    p_study.add_argument("name", nargs="?")
    sub.add_parser("bench", help="benchmarks: rollout (default), design or tune; options: pendjax bench rollout --help",
                   add_help=False)
    sub.add_parser("tune", help="a tuning study (options: pendjax tune --help)", add_help=False)
    args, rest = parser.parse_known_args(argv)
    if args.command == "info":
        if rest:
            parser.error(f"unrecognised arguments: {' '.join(rest)}")
        return _info(args)
    if args.command == "study":
        return _study(args, rest)
    if args.command == "tune":
        return _tune(rest)
    return _bench([r for r in rest if r != "--"])


if __name__ == "__main__":
    sys.exit(main())
