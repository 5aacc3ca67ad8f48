"""Bad inputs to the ``pendjax`` command, run in-process (``pendjax.cli.main``); a helper process only where
another live run is needed.

Every refusal must come before anything long runs: argparse errors, config
errors and run-folder errors all surface before the first compile.
"""

from __future__ import annotations

import numpy as np

from bad_input_helpers import CLIExit, a_file, cli, holder, scratch
from probes import raises

E = CLIExit
TUNE = ["tune", "--no-progress"]


def toml(text):
    path = scratch() / "c.toml"
    path.write_text(text)
    return path


def npz(content: bytes):
    path = scratch() / "t.npz"
    path.write_bytes(content)
    return path


def good_trajectory():
    from pendjax.animation import save_trajectory
    from pendjax.plants import cartpole_000
    from pendjax.sim import Trajectory

    path = scratch() / "t.npz"
    save_trajectory(path, Trajectory(ts=np.arange(3.0) * 0.1, xs=np.zeros((3, 4)), us=np.zeros((2, 1))), cartpole_000())
    return path


def truncated_trajectory():
    """A real trajectory file cut in half (as a full disk or a killed copy leaves it)."""
    from pendjax.animation import save_trajectory
    from pendjax.plants import cartpole_000
    from pendjax.sim import Trajectory

    path = scratch() / "t.npz"
    save_trajectory(path, Trajectory(ts=np.arange(3.0), xs=np.zeros((3, 4)), us=np.zeros((2, 1))), cartpole_000())
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    return path


def with_checkpoint():
    folder = scratch()
    (folder / "checkpoint.npz").write_bytes(b"not a checkpoint")
    return folder


def refused_while_another_run_holds(folder_args):
    """A live process holds the folder: ``pendjax tune`` into it is refused, and writes nothing there."""
    folder = scratch()
    with holder(folder):
        try:
            cli(*TUNE, *[a.replace("{folder}", str(folder)) for a in folder_args])
        finally:
            leftover = sorted(p.name for p in folder.iterdir() if p.name != ".pendjax-run.lock")
            assert not leftover, leftover


PROBES = [
    # ---------------------------------------------------------------- the command itself
    raises("cli/no-command", lambda: cli(), E, r"exit 2: .*the following arguments are required: command"),
    raises("cli/unknown-command", lambda: cli("tun"), E, r"exit 2: .*invalid choice: 'tun'"),
    raises("cli/info-extra-argument", lambda: cli("info", "--bogus"), E, r"exit 2: .*unrecognised arguments: --bogus"),
    raises("cli/study-unknown", lambda: cli("study", "run", "nope"), E, r"exit 2: .*unknown study 'nope'"),
    raises("cli/study-run-without-name", lambda: cli("study", "run"), E, r"exit 2: .*give a study name"),
    raises(
        "cli/study-list-with-a-name",
        lambda: cli("study", "list", "doc_000"),
        E,
        r"exit 2: pendjax study list: takes no arguments, got doc_000",
    ),
    raises(
        "cli/study-out-held-by-a-live-run",
        lambda: _study_while_held(),
        E,
        r"exit 2: pendjax study run doc_000: --out: .* is in use by another run \(pid \d+",
    ),
    raises(
        "cli/study-out-is-a-file",
        lambda: cli("study", "run", "doc_000", "--quick", "--out", a_file()),
        E,
        r"exit 2: pendjax study run doc_000: --out: .*a_file is a file, not a folder",
    ),
    raises("cli/study-unknown-action", lambda: cli("study", "start"), E, r"exit 2: .*invalid choice: 'start'"),
    raises(
        "cli/bench-misspelt",
        lambda: cli("bench", "rollot"),
        E,
        r"exit 2: .*(unknown benchmark 'rollot'|unrecognized arguments: rollot)",
    ),
    # ---------------------------------------------------------------- tune: flags and configs
    raises(
        "cli/tune-unknown-flag", lambda: cli(*TUNE, "--step", "3"), E, r"exit 2: .*unrecognized arguments: --step 3"
    ),
    raises(
        "cli/tune-set-without-equals",
        lambda: cli(*TUNE, "--set", "steps"),
        E,
        r"exit 2: pendjax tune: --set 'steps': expected KEY=VALUE",
    ),
    raises(
        "cli/tune-set-empty-key",
        lambda: cli(*TUNE, "--set", "=3"),
        E,
        r"exit 2: pendjax tune: (--set '=3': "
        r"expected KEY=VALUE|unknown config key\(s\) \[''\])",
    ),
    raises(
        "cli/tune-set-unknown-key",
        lambda: cli(*TUNE, "--set", "stepz=3"),
        E,
        r"exit 2: pendjax tune: unknown config key\(s\) \['stepz'\]",
    ),
    raises(
        "cli/tune-set-wrong-type",
        lambda: cli(*TUNE, "--set", "steps=abc"),
        E,
        r"exit 2: pendjax tune: steps: expected int, got 'abc'",
    ),
    raises(
        "cli/tune-set-negative-horizon",
        lambda: cli(*TUNE, "--set", "horizon=-1"),
        E,
        r"exit 2: pendjax tune: horizon: must be a positive number",
    ),
    raises(
        "cli/tune-set-unknown-plant",
        lambda: cli(*TUNE, "--set", 'plant="001"'),
        E,
        r"exit 2: pendjax tune: plant: unknown plant '001'",
    ),
    raises(
        "cli/tune-config-missing",
        lambda: cli(*TUNE, "--config", scratch() / "none.toml"),
        E,
        r"exit 2: pendjax tune: .*none\.toml: no such config file",
    ),
    raises(
        "cli/tune-config-not-toml",
        lambda: cli(*TUNE, "--config", toml("[[[")),
        E,
        r"exit 2: pendjax tune: .*c\.toml: not valid TOML",
    ),
    raises(
        "cli/tune-config-bad-key",
        lambda: cli(*TUNE, "--config", toml("bach = 3\n")),
        E,
        r"exit 2: pendjax tune: unknown config key\(s\) \['bach'\]",
    ),
    raises(
        "cli/tune-config-is-a-folder",
        lambda: cli(*TUNE, "--config", scratch()),
        E,
        r"exit 2: pendjax tune: .*is a folder, not a TOML config file",
    ),
    raises(
        "cli/tune-draws-without-diagnose",
        lambda: cli(*TUNE, "--draws", "4"),
        E,
        r"exit 2: .*--draws applies only with --diagnose",
    ),
    raises(
        "cli/tune-sharpness-without-diagnose",
        lambda: cli(*TUNE, "--sharpness", "5"),
        E,
        r"exit 2: .*--sharpness applies only with --diagnose",
    ),
    raises(
        "cli/tune-draws-one",
        lambda: cli(*TUNE, "--diagnose", "--draws", "1"),
        E,
        r"exit 2: .*(argument --draws: must be an integer >= 2, got '1'|--draws must be at least 2)",
    ),
    raises(
        "cli/tune-horizons-not-numbers",
        lambda: cli(*TUNE, "--diagnose", "--horizons", "0.5,long", "--out", scratch()),
        E,
        r"exit 2: pendjax tune: --horizons: expected comma-separated numbers, got '0\.5,long'",
    ),
    raises(
        "cli/tune-sharpness-negative",
        lambda: cli(*TUNE, "--diagnose", "--sharpness", "5,-1", "--out", scratch()),
        E,
        r"exit 2: pendjax tune: --sharpness: values must be positive",
    ),
    raises(
        "cli/tune-diagnose-and-resume",
        lambda: cli(*TUNE, "--diagnose", "--resume", scratch()),
        E,
        r"exit 2: .*--diagnose and --resume do not go together",
    ),
    # ---------------------------------------------------------------- tune: resuming
    raises(
        "cli/tune-resume-with-set",
        lambda: cli(*TUNE, "--resume", scratch(), "--set", "steps=6"),
        E,
        r"exit 2: pendjax tune: --resume continues a run with its stored config; --config and --set cannot "
        r"change it",
    ),
    raises(
        "cli/tune-resume-with-config",
        lambda: cli(*TUNE, "--resume", scratch(), "--config", toml("steps = 6\n")),
        E,
        r"exit 2: pendjax tune: --resume continues a run with its stored config",
    ),
    raises(
        "cli/tune-resume-missing-folder",
        lambda: cli(*TUNE, "--resume", scratch() / "gone"),
        E,
        r"exit 2: pendjax tune: .*gone.*(: no such run folder|: no checkpoint to resume from)",
    ),
    raises(
        "cli/tune-resume-empty-folder",
        lambda: cli(*TUNE, "--resume", scratch()),
        E,
        r"exit 2: pendjax tune: .*checkpoint\.npz: no checkpoint to resume from",
    ),
    raises(
        "cli/tune-resume-corrupt-checkpoint",
        lambda: cli(*TUNE, "--resume", with_checkpoint()),
        E,
        r"exit 2: pendjax tune: .*checkpoint\.npz: corrupt checkpoint",
    ),
    raises(
        "cli/tune-resume-and-another-out",
        lambda: cli(*TUNE, "--resume", scratch(), "--out", scratch()),
        E,
        r"exit 2: .*--resume .* continues the run in that folder; --out .* names another",
    ),
    # ---------------------------------------------------------------- tune: the run folder, before training
    raises(
        "cli/tune-out-is-a-file",
        lambda: cli(*TUNE, "--out", a_file()),
        E,
        r"exit 2: pendjax tune: --out: .*a_file is a file, not a folder",
    ),
    raises(
        "cli/tune-out-under-a-file",
        lambda: cli(*TUNE, "--out", a_file() / "run"),
        E,
        r"exit 2: pendjax tune: --out: cannot create .*: a part of its path is a file",
    ),
    raises(
        "cli/tune-out-has-a-finished-run",
        lambda: cli(*TUNE, "--out", with_checkpoint()),
        E,
        r"exit 2: pendjax tune: .*checkpoint\.npz exists: pass resume=True",
    ),
    raises(
        "cli/tune-out-held-by-a-live-run",
        lambda: refused_while_another_run_holds(["--out", "{folder}"]),
        E,
        r"exit 2: pendjax tune: --out: .* is in use by another run \(pid \d+ on .*, since .*\); wait for it",
    ),
    # ---------------------------------------------------------------- robust
    raises(
        "cli/robust-n-zero",
        lambda: cli("robust", "montecarlo", "--n", "0"),
        E,
        r"exit 2: .*argument --n: must be a positive integer, got '0'",
    ),
    raises(
        "cli/robust-n-float",
        lambda: cli("robust", "montecarlo", "--n", "1e3"),
        E,
        r"exit 2: .*argument --n: (must be a positive integer, got|invalid _?\w* ?value:) '1e3'",
    ),
    raises(
        "cli/robust-misspelt-flag",
        lambda: cli("robust", "basin", "--resolutoin", "4"),
        E,
        r"exit 2: .*unrecognised arguments: --resolutoin 4",
    ),
    raises(
        "cli/robust-flag-of-another-action",
        lambda: cli("robust", "basin", "--n", "5"),
        E,
        r"exit 2: .*--n do\(es\) not apply to basin",
    ),
    raises(
        "cli/robust-spread-for-basin",
        lambda: cli("robust", "basin", "--spread", "m=0.1"),
        E,
        r"exit 2: .*--spread do\(es\) not apply to basin",
    ),
    raises(
        "cli/robust-spread-without-value",
        lambda: cli("robust", "montecarlo", "--spread", "m"),
        E,
        r"exit 2: .*argument --spread: expected FIELD=S \(e\.g\. m=0\.3\), got 'm'",
    ),
    raises(
        "cli/robust-spread-not-a-number",
        lambda: cli("robust", "montecarlo", "--spread", "m=abc"),
        E,
        r"exit 2: .*argument --spread: the spread of 'm' must be a number, got 'abc'",
    ),
    raises(
        "cli/robust-spread-negative",
        lambda: cli("robust", "montecarlo", "--spread", "m=-0.1"),
        E,
        r"exit 2: .*argument --spread: the spread of 'm' must be a finite number >= 0",
    ),
    raises(
        "cli/robust-spread-unknown-field",
        lambda: cli("robust", "montecarlo", "--spread", "mass=0.1", "--out", scratch()),
        E,
        r"exit 2: pendjax robust: spreads: CartPole has no field 'mass'",
    ),
    raises(
        "cli/robust-spread-draws-negative-masses",
        lambda: cli("robust", "montecarlo", "--spread", "m=1.5", "--n", "64", "--out", scratch()),
        E,
        r"exit 2: pendjax robust: spreads=\{'m': 1\.5\} .* draws plants outside the model's range",
    ),
    raises(
        "cli/robust-resolution-one",
        lambda: cli("robust", "basin", "--resolution", "1"),
        E,
        r"exit 2: .*argument --resolution: must be an integer >= 2, got '1'",
    ),
    raises(
        "cli/robust-duration-negative",
        lambda: cli("robust", "basin", "--duration", "-1"),
        E,
        r"exit 2: .*argument --duration: must be a positive number, got '-1'",
    ),
    raises(
        "cli/robust-duration-nan",
        lambda: cli("robust", "basin", "--duration", "nan"),
        E,
        r"exit 2: .*argument --duration: must be a positive number, got 'nan'",
    ),
    raises(
        "cli/robust-chunk-size-zero",
        lambda: cli("robust", "basin", "--chunk-size", "0"),
        E,
        r"exit 2: .*argument --chunk-size: must be a positive integer",
    ),
    raises(
        "cli/robust-pole-not-a-number",
        lambda: cli("robust", "basin", "--pole", "fast"),
        E,
        r"exit 2: .*argument --pole: (must be a number, got|invalid _?\w* ?value:) 'fast'",
    ),
    raises(
        "cli/robust-pole-inf",
        lambda: cli("robust", "basin", "--pole=-inf"),
        E,
        r"exit 2: .*argument --pole: must be a finite number",
    ),
    raises("cli/robust-unknown-action", lambda: cli("robust", "basins"), E, r"exit 2: .*invalid choice: 'basins'"),
    raises(
        "cli/robust-out-is-a-file",
        lambda: cli("robust", "basin", "--resolution", "4", "--out", a_file()),
        E,
        r"exit 2: pendjax robust: --out: .*a_file is a file, not a folder",
    ),
    raises(
        "cli/robust-out-held-by-a-live-run",
        lambda: _robust_while_held(),
        E,
        r"exit 2: pendjax robust: --out: .* is in use by another run \(pid \d+",
    ),
    # ---------------------------------------------------------------- animate
    raises("cli/animate-no-files", lambda: cli("animate"), E, r"exit 2: .*the following arguments are required: files"),
    raises(
        "cli/animate-missing-file",
        lambda: cli("animate", scratch() / "none.npz", "--out", scratch() / "a.gif"),
        E,
        r"exit 2: pendjax animate: .*none\.npz: no such file",
    ),
    raises(
        "cli/animate-truncated-file",
        lambda: cli("animate", truncated_trajectory(), "--out", scratch() / "a.gif"),
        E,
        r"exit 2: pendjax animate: .*t\.npz: not a pendjax trajectory file, or truncated",
    ),
    raises(
        "cli/animate-not-an-npz",
        lambda: cli("animate", npz(b"hello"), "--out", scratch() / "a.gif"),
        E,
        r"exit 2: pendjax animate: .*t\.npz: not a pendjax trajectory file",
    ),
    raises(
        "cli/animate-foreign-npz",
        lambda: cli("animate", _foreign_npz(), "--out", scratch() / "a.gif"),
        E,
        r"exit 2: pendjax animate: .*t\.npz: not a pendjax trajectory file",
    ),
    raises(
        "cli/animate-a-folder",
        lambda: cli("animate", scratch(), "--out", scratch() / "a.gif"),
        E,
        r"exit 2: pendjax animate: .*(is a folder, not a trajectory file|Is a directory)",
    ),
    raises(
        "cli/animate-out-not-gif",
        lambda: cli("animate", truncated_trajectory(), "--out", scratch() / "a.mp4"),
        E,
        r"exit 2: .*--out must end in \.gif",
    ),
    raises(
        "cli/animate-out-under-a-file",
        lambda: cli("animate", truncated_trajectory(), "--out", a_file() / "a.gif"),
        E,
        r"exit 2: pendjax animate: --out: .*a_file is a file, not a folder",
    ),
    raises(
        "cli/animate-fps-zero",
        lambda: cli("animate", good_trajectory(), "--fps", "0", "--out", scratch() / "a.gif"),
        E,
        r"exit 2: .*(argument --fps: must be a positive integer, got '0'|fps must be a positive integer)",
    ),
    raises(
        "cli/animate-speed-negative",
        lambda: cli("animate", good_trajectory(), "--speed=-2", "--out", scratch() / "a.gif"),
        E,
        r"exit 2: .*(argument --speed: must be a positive number, got '-2'|speed must be positive)",
    ),
    raises(
        "cli/animate-duration-zero",
        lambda: cli("animate", good_trajectory(), "--duration", "0", "--out", scratch() / "a.gif"),
        E,
        r"exit 2: .*argument --duration: must be a positive number, got '0'",
    ),
]


def _foreign_npz():
    import io

    buf = io.BytesIO()
    np.savez(buf, a=np.arange(3))
    return npz(buf.getvalue())


def _study_while_held():
    folder = scratch()
    with holder(folder):
        cli("study", "run", "doc_000", "--quick", "--out", folder)


def _robust_while_held():
    folder = scratch()
    with holder(folder):
        cli("robust", "basin", "--resolution", "4", "--duration", "0.01", "--out", folder)
