"""The ``pendjax`` command.

``pendjax info``                      versions, devices, x64 state
``pendjax study list``                the studies
``pendjax study run NAME [...]``      run a study (``--quick``, ``--out DIR``)
``pendjax bench [rollout|design|tune|basin|smooth|compiles|first-call] [...]``  benchmarks (JSON + table)
``pendjax tune [--config F.toml] [...]``   a tuning study: tuned vs classical, JSON + table + figures
``pendjax tune --resume DIR``               continue an interrupted run
``pendjax tune --diagnose [...]``           the gradient's health at the start, instead of tuning
``pendjax robust basin|montecarlo|margins|sampling``  robustness at scale, JSON + PNG
``pendjax robust|tune ... --distributed``  one run over several processes (docs/distributed.md)
``pendjax animate FILE.npz [...] --out X.gif``  saved trajectories side by side as a GIF

Each command ends by naming every file it wrote (found in its output
folder: new or changed since it started).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
from collections.abc import Sequence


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


def _at_least(minimum: int, words: str = ""):
    """An argparse type: an integer >= ``minimum``, the error saying ``must be WORDS`` (default "an integer >= M")."""
    words = words or f"an integer >= {minimum}"

    def parse(text):
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be {words}, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be {words}, got {text!r}")
        return value

    return parse


_positive_int = _at_least(1, "a positive integer")
_non_negative_int = _at_least(0)


def _finite_float(text):
    import math

    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    return value


def _positive_float(text):
    try:
        value = _finite_float(text)
    except argparse.ArgumentTypeError:
        value = float("nan")
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text!r}")
    return value


def _spread(text):
    """``FIELD=S`` -> ``(FIELD, S)`` with S a finite number >= 0."""
    import math

    name, sep, value = text.partition("=")
    if not sep or not name.strip():
        raise argparse.ArgumentTypeError(f"expected FIELD=S (e.g. m=0.3), got {text!r}")
    try:
        s = float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"the spread of {name!r} must be a number, got {value!r}") from None
    if not (math.isfinite(s) and s >= 0):
        raise argparse.ArgumentTypeError(f"the spread of {name!r} must be a finite number >= 0, got {value!r}")
    return name.strip(), s


def _given_only_with(parser, args, flags, condition, what):
    """An argparse error for each flag (default None) that was given where it has no effect."""
    for flag in flags:
        if getattr(args, flag.lstrip("-").replace("-", "_")) is not None and not condition:
            parser.error(f"{flag} applies only {what}")


def _host_port(text):
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise argparse.ArgumentTypeError(
            f"expected HOST:PORT with a port in 1..65535 (e.g. 10.0.0.1:1234), got {text!r}"
        )
    return text


def _add_distributed_flags(p) -> None:
    """``--distributed`` and the layout flags (default: what JAX finds, SLURM and Open MPI included)."""
    p.add_argument(
        "--distributed",
        action="store_const",
        const=True,
        default=None,
        help="join a multi-process run (jax.distributed; start the same command in every process): "
        "the batch is split over every device of every process and process 0 writes the results",
    )
    p.add_argument(
        "--coordinator",
        type=_host_port,
        default=None,
        metavar="HOST:PORT",
        help="with --distributed: address of process 0 (default: JAX_COORDINATOR_ADDRESS, SLURM, Open MPI)",
    )
    p.add_argument(
        "--num-processes",
        type=_positive_int,
        default=None,
        metavar="N",
        help="with --distributed: number of processes (default: found by JAX)",
    )
    p.add_argument(
        "--process-id",
        type=_non_negative_int,
        default=None,
        metavar="I",
        help="with --distributed: this process's index, 0 .. N-1 (default: found by JAX)",
    )


def _start_distributed(p, args) -> bool:
    """Join the multi-process run if ``--distributed``; True if this process writes (process 0, or alone)."""
    _given_only_with(
        p, args, ("--coordinator", "--num-processes", "--process-id"), args.distributed, "with --distributed"
    )
    if not args.distributed:
        return True
    if args.num_processes is not None and args.process_id is not None and args.process_id >= args.num_processes:
        p.error(f"--process-id must be below --num-processes ({args.num_processes}), got {args.process_id}")
    from . import distributed

    try:
        info = distributed.initialize(args.coordinator, args.num_processes, args.process_id)
    except ValueError as e:
        p.error(
            str(e)
            .replace("coordinator_address", "--coordinator")
            .replace("num_processes", "--num-processes")
            .replace("process_id", "--process-id")
        )
    print(
        f"{p.prog}: process {info.process_id} of {info.process_count} ({info.local_device_count} of "
        f"{info.device_count} devices here)",
        file=sys.stderr,
    )
    return info.process_id == 0


def _files(folder) -> dict:
    """Every file under ``folder`` (relative path -> identity), to tell later which ones a command wrote."""
    from pathlib import Path

    from .storage import LOCK_NAME

    folder = Path(folder)
    found = {}
    if folder.is_dir():
        for path in folder.rglob("*"):
            # Temporaries of the atomic writes start with a dot, like the lock: neither is a result.
            if path.is_file() and not path.name.startswith(".") and path.name != LOCK_NAME:
                st = path.stat()
                # Atomic writes replace the file: a new inode, even within the clock's resolution.
                found[path.relative_to(folder).as_posix()] = (st.st_ino, st.st_mtime_ns, st.st_size)
    return found


def _wrote(folder, before: dict) -> str:
    """``"wrote DIR/a.json, b.png"``: the files under ``folder`` that are new or changed since ``before``."""
    after = _files(folder)
    names = sorted(k for k, v in after.items() if before.get(k) != v)
    if not names:
        return f"wrote nothing to {folder}"
    return f"wrote {folder}/" + ", ".join(names)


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
        if args.name or rest:
            print(
                f"pendjax study list: takes no arguments, got {' '.join(([args.name] if args.name else []) + rest)}",
                file=sys.stderr,
            )
            return 2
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
    from .studies import (
        bench_basin,
        bench_compiles,
        bench_design,
        bench_first_call,
        bench_rollout,
        bench_smooth,
        bench_tune,
    )

    benches = {
        "rollout": bench_rollout,
        "design": bench_design,
        "tune": bench_tune,
        "basin": bench_basin,
        "smooth": bench_smooth,
        "compiles": bench_compiles,
        "first-call": bench_first_call,
    }
    if rest and not rest[0].startswith("-") and rest[0] not in benches:
        print(f"pendjax bench: unknown benchmark {rest[0]!r}; known: {', '.join(benches)}", file=sys.stderr)
        return 2
    which = rest[0] if rest and rest[0] in benches else "rollout"
    if rest and rest[0] in benches:
        rest = rest[1:]
    benches[which].main(rest)
    return 0


def __getattr__(name):
    # The main job's configuration lives with the configurations (pendjax.tune.DEFAULT_TUNE); this name stays
    # importable from here for code written before it moved.
    if name == "DEFAULT_TUNE":
        from .tune.config import DEFAULT_TUNE

        return DEFAULT_TUNE
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _tune(rest) -> int:
    import json
    from pathlib import Path

    import jax

    jax.config.update("jax_enable_x64", True)
    from .storage import run_lock
    from .tune import DEFAULT_TUNE, CheckpointError, ConfigError, TuneConfig, load_config, tune
    from .tune.checkpoint import read_checkpoint_meta
    from .tune.report import write_report

    p = argparse.ArgumentParser(
        prog="pendjax tune",
        description="tune a controller family by gradient descent and "
        "compare it with the classical design on held-out states under hard limits",
    )
    p.add_argument(
        "--config",
        type=Path,
        help="TOML file with TuneConfig keys (default: the 000 LQR study); "
        "plant and family may name factories 'package.module:function'",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="run folder (default results/tune); a folder another live run is using is refused",
    )
    p.add_argument("--resume", type=Path, metavar="DIR", help="continue the run in DIR with its stored config")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a config key (VALUE as JSON, e.g. --set steps=50 --set family='\"poles\"')",
    )
    p.add_argument("--no-progress", action="store_true")
    p.add_argument(
        "--diagnose",
        action="store_true",
        help="measure the gradient's health at the starting parameters instead of tuning "
        "(finite differences, SNR across draws, horizon and sharpness sweeps); writes "
        "diagnosis.json, diagnosis.md and diagnosis.png to --out",
    )
    p.add_argument("--draws", type=_at_least(2), default=None, help="batch draws for --diagnose (default 8)")
    p.add_argument(
        "--horizons",
        default=None,
        metavar="T1,T2,...",
        help="horizons [s] for --diagnose (default: 10, 25, 50, 75 and 100 %% of the config's)",
    )
    p.add_argument(
        "--sharpness",
        default=None,
        metavar="S1,S2,...",
        help="surrogate sharpness values for --diagnose ('' for none; default: ×¼ … ×4 the config's)",
    )
    _add_distributed_flags(p)
    args = p.parse_args(rest)
    if args.diagnose and args.resume:
        p.error("--diagnose and --resume do not go together")
    if args.diagnose and args.distributed:
        p.error("--distributed applies to tuning, not to --diagnose (run the diagnosis in one process)")
    primary = _start_distributed(p, args)  # before anything starts JAX's devices
    _given_only_with(p, args, ("--draws", "--horizons", "--sharpness"), args.diagnose, "with --diagnose")
    if args.resume is not None and args.out is not None and args.out.resolve() != args.resume.resolve():
        p.error(
            f"--resume {args.resume} continues the run in that folder; --out {args.out} names another "
            "(give one of them)"
        )
    try:
        if args.resume:
            if args.config is not None or args.set:
                raise ConfigError(
                    "--resume continues a run with its stored config; --config and --set cannot "
                    "change it (start a new run with --out instead)"
                )
            out = args.resume
            if not out.is_dir():
                raise CheckpointError(f"--resume {out}: no such run folder")
            stored = read_checkpoint_meta(out / "checkpoint.npz").get("identity", {}).get("config")
            if stored is None:
                raise CheckpointError(
                    f"{out}: this run was started from Python with a Problem, not a config; "
                    "resume it there with tune(problem, ..., out=..., resume=True)"
                )
            config = TuneConfig.from_dict(stored)
        else:
            out = args.out if args.out is not None else Path("results") / "tune"
            raw = dict(DEFAULT_TUNE) if args.config is None else load_config(args.config).to_dict()
            for item in args.set:
                key, sep, value = item.partition("=")
                if not sep or not key.strip():
                    raise ConfigError(f"--set {item!r}: expected KEY=VALUE")
                try:
                    raw[key.strip()] = json.loads(value)
                except json.JSONDecodeError:
                    raw[key.strip()] = value
            config = TuneConfig.from_dict(raw)
        horizons, sharpness = _floats(args.horizons, "--horizons"), _floats(args.sharpness, "--sharpness")
        # The folder is checked and locked before anything runs, and held through the report: a second run
        # into it is refused, and a file or unwritable path is an error now, not after training.
        # With --distributed only process 0 locks and writes; the others compute their part and read the same
        # folder on --resume (a filesystem every process sees).
        before = _files(out)
        with run_lock(out, "--resume" if args.resume else "--out") if primary else contextlib.nullcontext():
            if args.diagnose:
                return _diagnose(config, out, 8 if args.draws is None else args.draws, horizons, sharpness, before)
            result = tune(config, out=out, resume=bool(args.resume), progress=not args.no_progress)
            if not primary:
                return 0
            report = write_report(result, out)
    except ValueError as e:  # ConfigError, CheckpointError, RunFolderError, and the checks' own
        print(f"pendjax tune: {e}", file=sys.stderr)
        return 2
    print(report["text"])
    print(_wrote(out, before))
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


def _diagnose(config, out, draws, horizons=None, sharpness=None, before=None) -> int:
    from . import plots, storage
    from .tune import diagnose

    problem = config.problem()
    d = diagnose(problem, draws=draws, horizons=horizons, sharpness=sharpness)
    storage.save_json(
        out / "diagnosis.json", {"config": config.to_dict(), **d.to_dict(), "metadata": storage.run_metadata()}
    )
    storage.save_text(out / "diagnosis.md", d.text())
    storage.save_figure(plots.plot_diagnosis(d, title=f"gradient health: {problem.describe()}"), out / "diagnosis.png")
    print(d.text())
    print(_wrote(out, {} if before is None else before))
    return 0


#: Which flags of ``pendjax robust`` each action reads (the others are errors, not silently ignored).
_DISTRIBUTED_FLAGS = {"distributed", "coordinator", "num_processes", "process_id"}
_ROBUST_FLAGS = {
    "basin": {"pole", "resolution", "duration", "chunk_size", "shard", "out"} | _DISTRIBUTED_FLAGS,
    "montecarlo": {"pole", "n", "spread", "theta0_deg", "duration", "chunk_size", "shard", "out"} | _DISTRIBUTED_FLAGS,
    "sampling": {"duration", "out"} | _DISTRIBUTED_FLAGS,
    "margins": {"out"} | _DISTRIBUTED_FLAGS,
}


def _robust(rest) -> int:
    from pathlib import Path

    import jax

    jax.config.update("jax_enable_x64", True)
    from . import storage
    from .controllers import presets
    from .plants import cartpole_000

    p = argparse.ArgumentParser(
        prog="pendjax robust",
        description="robustness of the 000 pole-placement design "
        "(0.45 N) at scale; margins runs the robustness study (its own flags follow)",
    )
    p.add_argument("what", choices=["basin", "montecarlo", "margins", "sampling"])
    p.add_argument("--pole", type=_finite_float, default=None, help="000 design: all poles at this value (default -10)")
    p.add_argument("--resolution", type=_at_least(2), default=None, help="basin grid per axis (default 128)")
    p.add_argument("--n", type=_positive_int, default=None, help="Monte Carlo draws (default 10000)")
    p.add_argument(
        "--spread",
        action="append",
        type=_spread,
        default=None,
        metavar="FIELD=S",
        help="relative spread of a plant field (default m=0.3 and l=0.3)",
    )
    p.add_argument("--theta0-deg", type=_finite_float, default=None, help="Monte Carlo initial angle (default 30)")
    p.add_argument("--duration", type=_positive_float, default=None, help="simulated seconds (default 3)")
    p.add_argument("--chunk-size", type=_positive_int, default=None, help="rollouts per chunk (default 16384)")
    p.add_argument(
        "--shard", action="store_const", const=True, default=None, help="spread each chunk over all local devices"
    )
    p.add_argument("--out", type=Path, default=None, help="output folder (default results/robust)")
    _add_distributed_flags(p)
    args, extra = p.parse_known_args(rest)
    given = {k for k, v in vars(args).items() if v is not None and k != "what"}
    unused = sorted(given - _ROBUST_FLAGS[args.what])
    if unused:
        p.error(f"{', '.join('--' + k.replace('_', '-') for k in unused)} do(es) not apply to {args.what}")
    if extra and args.what != "margins":
        p.error(f"unrecognised arguments: {' '.join(extra)}")
    primary = _start_distributed(p, args)  # before anything starts JAX's devices
    out = args.out if args.out is not None else Path("results") / "robust"
    pole = -10.0 if args.pole is None else args.pole
    duration = 3.0 if args.duration is None else args.duration
    try:
        if args.what == "margins":
            import tempfile

            from .studies import robustness

            if not primary:  # the study writes its files itself: the other processes' copies are thrown away
                with tempfile.TemporaryDirectory() as scratch, contextlib.redirect_stdout(None):
                    robustness.main(["--out", scratch] + extra)
                return 0
            before = _files(out)
            with storage.run_lock(out, "--out"):
                robustness.main(["--out", str(out)] + extra)
            print(_wrote(out, before))
            return 0
        kw = dict(
            duration=duration,
            chunk_size=16_384 if args.chunk_size is None else args.chunk_size,
            shard=bool(args.shard),
            progress=True,
        )
        plant = cartpole_000()
        # Checked (and held) before the rollouts, not found bad after them; with --distributed by process 0,
        # the one that writes.
        before = _files(out)
        with storage.run_lock(out, "--out") if primary else contextlib.nullcontext():
            ctrl = presets.pole_placement_000(pole) if args.what != "sampling" else None
            if args.what == "basin":
                _robust_basin(args, out, plant, ctrl, pole, kw, primary)
            elif args.what == "montecarlo":
                _robust_montecarlo(args, out, plant, ctrl, pole, kw, primary)
            else:
                _robust_sampling(out, duration, primary)
    except ValueError as e:
        print(f"pendjax robust: {e}", file=sys.stderr)
        return 2
    if primary:
        print(_wrote(out, before))
    return 0


def _robust_basin(args, out, plant, ctrl, pole, kw, primary=True):
    from . import plots, robust, storage

    res = robust.basin(
        plant,
        ctrl,
        theta_range=(-1.2, 1.2),
        theta_dot_range=(-10, 10),
        resolution=128 if args.resolution is None else args.resolution,
        **kw,
    )
    if not primary:
        return
    storage.save_json(
        out / "basin.json",
        {
            "theta": res.theta,
            "theta_dot": res.theta_dot,
            "success": res.success,
            "area_fraction": res.area_fraction,
            "area": res.area,
            "pole": pole,
            "metadata": storage.run_metadata(),
        },
    )
    storage.save_figure(plots.plot_basin(res, title=f"000, poles at {pole:g}, |F| ≤ 0.45 N"), out / "basin.png")
    print(f"basin: {100 * res.area_fraction:.1f}% of the grid, area {res.area:.3g} rad²/s")


def _robust_montecarlo(args, out, plant, ctrl, pole, kw, primary=True):
    import jax.numpy as jnp
    import numpy as np

    from . import plots, robust, storage

    spreads = dict(args.spread) if args.spread else {"m": 0.3, "l": 0.3}
    theta0 = 30.0 if args.theta0_deg is None else args.theta0_deg
    n = 10_000 if args.n is None else args.n
    x0 = jnp.array([0.0, np.deg2rad(theta0), 0.0, 0.0])
    mc = robust.monte_carlo(plant, ctrl, x0, spreads=spreads, n=n, **kw)
    if not primary:
        return
    storage.save_json(out / "montecarlo.json", {"spreads": spreads, **mc.summary(), "metadata": storage.run_metadata()})
    storage.save_figure(
        plots.plot_outcome_histogram(
            mc.outcome.angle_itae,
            mc.outcome.success,
            title=f"000 poles at {pole:g}, θ0 = {theta0:g}°, spreads {spreads}: {100 * mc.success_rate:.1f}% recover",
        ),
        out / "montecarlo.png",
    )
    print(
        f"Monte Carlo over {n} plants ({spreads}): success {100 * mc.success_rate:.1f}%, "
        f"angle ITAE quantiles {mc.angle_itae_quantiles}; worst: {mc.worst[0] if mc.worst else None}"
    )


def _robust_sampling(out, duration, primary=True):
    import jax.numpy as jnp

    from . import plots, robust, storage
    from .controllers import presets
    from .plants import cartpole_003

    periods = [0.1, 0.05, 0.02, 0.01, 0.005]
    res = robust.sampling_sweep(
        cartpole_003(),
        lambda T0: presets.predictive_003(period=T0, horizon=10),
        periods,
        jnp.array([[0.0, 0.05, 0.0, 0.0]]),
        duration=duration,
    )
    if not primary:
        return
    storage.save_json(out / "sampling.json", {"periods": res, "metadata": storage.run_metadata()})
    fig = plots._figure(1, 1, (5.5, 3.4))[0]
    ax = fig.axes[0]
    ax.semilogx(list(res), [r["success_rate"] for r in res.values()], "o-")
    ax.set_xlabel("sampling period T0 [s]")
    ax.set_ylabel("holds upright (1) / falls (0)")
    ax.set_title("003 predictive control, N = 10, λ = 0.1", fontsize=10)
    ax.grid(True, alpha=0.3)
    storage.save_figure(fig, out / "sampling.png")
    for T0, r in res.items():
        print(f"T0 = {T0:g} s: {'holds' if r['success_rate'] == 1 else 'falls'}")


def _animate(rest) -> int:
    from pathlib import Path

    p = argparse.ArgumentParser(
        prog="pendjax animate",
        description="render saved trajectories (.npz, written by "
        "pendjax.animation.save_trajectory or any study) side by side as an animated GIF",
    )
    p.add_argument("files", nargs="+", type=Path, help="trajectory files, one panel each")
    p.add_argument("--out", type=Path, default=Path("animation.gif"), help="output GIF (default animation.gif)")
    p.add_argument("--fps", type=_positive_int, default=15)
    p.add_argument("--speed", type=_positive_float, default=1.0, help="playback speed, 2 = twice real time")
    p.add_argument("--duration", type=_positive_float, help="simulated seconds to show (default: the longest)")
    p.add_argument("--title", default=None)
    p.add_argument("--input-label", default="u", help="name and unit of the input, e.g. 'F [N]'")
    p.add_argument(
        "--plant-type",
        action="append",
        default=[],
        metavar="MODULE:CLASS",
        help="a plant class to rebuild the files' plants with (repeatable), e.g. user_rig:MotorPendulum; "
        "needed only when the module a file records is not importable as it is named",
    )
    args = p.parse_args(rest)
    from .animation import animate, import_plant_class, load_trajectory
    from .storage import writable_folder

    if args.out.suffix.lower() != ".gif":
        p.error(f"--out must end in .gif, got {str(args.out)!r}")
    try:
        writable_folder(args.out.parent, "--out")  # before the files are read and the frames drawn
        types = [
            import_plant_class(
                spec,
                "--plant-type",
                hint="make the module importable (PYTHONPATH, or run python -m pendjax.cli from its folder)",
            )
            for spec in args.plant_type
        ]
        loaded = [load_trajectory(f, plant_types=types) for f in args.files]
        labels = [label or f.stem for (_, _, label), f in zip(loaded, args.files)]
        path = animate(
            [t for t, _, _ in loaded],
            [pl for _, pl, _ in loaded],
            labels,
            args.out,
            fps=args.fps,
            speed=args.speed,
            duration=args.duration,
            title=args.title,
            input_label=args.input_label,
        )
    except ValueError as e:
        print(f"pendjax animate: {e}", file=sys.stderr)
        return 2
    print(f"wrote {path}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    _use_all_cores()
    from .compilation_cache import enable_compilation_cache

    enable_compilation_cache()  # PENDJAX_COMPILATION_CACHE=0 opts out
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(
        prog="pendjax",
        description="JAX workbench for differentiable tuning of pendulum controllers",
        epilog="Compiled programs are kept in JAX's persistent cache (~/.cache/pendjax/jax) "
        "so a repeated run starts faster; PENDJAX_COMPILATION_CACHE=0 opts out, "
        "PENDJAX_COMPILATION_CACHE=DIR moves it.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    p_info = sub.add_parser("info", help="versions, devices and the x64 flag")
    p_info.add_argument("--x64", action="store_true", help="enable float64 before reporting")
    p_study = sub.add_parser("study", help="list or run the studies")
    p_study.add_argument("action", choices=["list", "run"])
    p_study.add_argument("name", nargs="?")
    sub.add_parser(
        "bench",
        help="benchmarks: rollout (default), design, tune, basin, smooth, compiles or first-call; options: pendjax bench rollout --help",
        add_help=False,
    )
    sub.add_parser("tune", help="a tuning study (options: pendjax tune --help)", add_help=False)
    sub.add_parser(
        "robust", help="robustness: basin, montecarlo, margins, sampling (pendjax robust --help)", add_help=False
    )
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
