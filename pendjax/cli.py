"""The ``pendjax`` command.

``pendjax info``                      versions, devices, x64 state
``pendjax study list``                the studies
``pendjax study run NAME [...]``      run a study (``--quick``, ``--out DIR``)
``pendjax bench [rollout|design] [...]``  benchmarks (JSON + table)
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
    from .studies import bench_design, bench_rollout

    which = rest[0] if rest and rest[0] in ("rollout", "design") else "rollout"
    if rest and rest[0] in ("rollout", "design"):
        rest = rest[1:]
    (bench_design if which == "design" else bench_rollout).main(rest)
    return 0


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(prog="pendjax", description="JAX workbench for differentiable tuning of pendulum controllers")
    sub = parser.add_subparsers(dest="command", required=True)
    p_info = sub.add_parser("info", help="versions, devices and the x64 flag")
    p_info.add_argument("--x64", action="store_true", help="enable float64 before reporting")
    p_study = sub.add_parser("study", help="list or run the studies")
    p_study.add_argument("action", choices=["list", "run"])
    p_study.add_argument("name", nargs="?")
    sub.add_parser("bench", help="benchmarks: rollout (default) or design; options: pendjax bench rollout --help",
                   add_help=False)
    args, rest = parser.parse_known_args(argv)
    if args.command == "info":
        if rest:
            parser.error(f"unrecognised arguments: {' '.join(rest)}")
        return _info(args)
    if args.command == "study":
        return _study(args, rest)
    return _bench([r for r in rest if r != "--"])


if __name__ == "__main__":
    sys.exit(main())
