"""Several processes on jax.distributed: the same Monte Carlo, basin and tuning as one process (pendjax.distributed)."""

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pendjax import distributed

WORKER = Path(__file__).with_name("distributed_worker.py")
ROOT = Path(__file__).resolve().parents[1]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _start(out, run, *extra):
    env = {
        **os.environ,
        "JAX_PLATFORMS": "cpu",
        "PENDJAX_HOST_DEVICES": "1",
        "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
    }
    # One CPU device per process, whatever the parent's XLA_FLAGS (the pytest process may force two).
    env["XLA_FLAGS"] = " ".join(
        f for f in env.get("XLA_FLAGS", "").split() if "xla_force_host_platform_device_count" not in f
    )
    return subprocess.Popen(
        [sys.executable, str(WORKER), str(out), str(run), *map(str, extra)],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The worker once alone and as two processes of one run, all three started at once (they share the cores)."""
    tmp = tmp_path_factory.mktemp("distributed")
    port = _free_port()
    procs = {
        "one": _start(tmp / "one.json", tmp / "run-one"),
        "p0": _start(tmp / "p0.json", tmp / "run-two", 0, 2, port),
        "p1": _start(tmp / "p1.json", tmp / "run-two", 1, 2, port),
    }
    logs = {}
    try:
        for name, p in procs.items():
            logs[name] = p.communicate(timeout=300)[0]
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
    for name, p in procs.items():
        assert p.returncode == 0, f"{name} failed:\n{logs[name][-3000:]}"
    return {name: json.loads((tmp / f"{name}.json").read_text()) for name in procs}, tmp


def _close(a, b, rtol=1e-9, atol=1e-12):
    np.testing.assert_allclose(np.asarray(a, float), np.asarray(b, float), rtol=rtol, atol=atol)


def test_two_processes_run_as_one_and_each_holds_the_whole_result(runs):
    res, tmp = runs
    one = res["one"]
    assert one["process_count"] == 1
    for name in ("p0", "p1"):
        two = res[name]
        assert two["process_count"] == 2
        # Monte Carlo: every rollout's outcome, in order, on every process.
        assert two["mc"]["success"] == one["mc"]["success"]
        _close(two["mc"]["itae"], one["mc"]["itae"])
        _close(two["mc"]["final_state"], one["mc"]["final_state"])
        assert two["mc"]["success_rate"] == one["mc"]["success_rate"]
        assert two["basin"] == one["basin"]
        assert two["user"]["success"] == one["user"]["success"]  # a user's plant and controller, same path
        _close(two["user"]["itae"], one["user"]["itae"])
        # Tuning: the gradient of a step's draw, reduced over the global mesh, then a short run's history and
        # parameters (every process applies the same update).
        _close(two["loss"], one["loss"])
        for g2, g1 in zip(two["grad"], one["grad"]):
            _close(g2, g1, rtol=1e-8, atol=1e-14)
        _close(two["history"], one["history"], rtol=1e-8, atol=1e-14)
        for t2, t1 in zip(two["tuned"], one["tuned"]):
            _close(t2, t1, rtol=1e-8)
        _close(two["test"], one["test"])
    # Only process 0 writes the run folder (and the one lock file is its).
    assert (tmp / "run-two" / "checkpoint.npz").exists() and (tmp / "run-two" / "history.json").exists()


def test_process_span_is_contiguous_balanced_and_covers_the_batch():
    for batch in (0, 1, 5, 7, 64):
        for count in (1, 2, 3, 8):
            spans = [distributed.process_span(batch, i, count) for i in range(count)]
            assert spans[0][0] == 0 and spans[-1][1] == batch
            assert all(a[1] == b[0] for a, b in zip(spans, spans[1:]))
            sizes = [hi - lo for lo, hi in spans]
            assert max(sizes) - min(sizes) <= 1 and sizes == sorted(sizes, reverse=True)
    assert distributed.process_span(10) == (0, 10)  # this (one-process) run


def test_one_process_helpers_are_the_identity():
    import jax.numpy as jnp

    tree = {"a": np.arange(3.0), "b": (np.ones((3, 2)),)}
    assert distributed.gather(tree, 3) is tree
    assert distributed.constrain_batch(tree, 3) is tree
    assert distributed.any_process(True) and not distributed.any_process(False)
    assert distributed.is_primary() and not distributed.is_distributed()
    x = jnp.arange(4.0)
    assert distributed.constrain_batch(x, 4) is x


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"coordinator_address": "localhost"}, "coordinator_address must be 'HOST:PORT'"),
        ({"coordinator_address": "host:0"}, "coordinator_address must be 'HOST:PORT'"),
        ({"coordinator_address": 1234}, "coordinator_address must be a string"),
        ({"num_processes": 0}, "num_processes must be an integer >= 1"),
        ({"num_processes": 2.0}, "num_processes must be an integer >= 1"),
        ({"process_id": -1}, "process_id must be an integer >= 0"),
        ({"process_id": True}, "process_id must be an integer >= 0"),
        ({"num_processes": 2, "process_id": 2}, r"process_id must be below num_processes \(2\)"),
        ({"timeout_s": 0}, "timeout_s must be an integer >= 1"),
    ],
)
def test_initialize_names_the_bad_argument(kwargs, match):
    with pytest.raises(ValueError, match=match):
        distributed.initialize(**kwargs)


def test_initialize_after_jax_started_is_a_clear_error():
    import jax

    jax.devices()  # this test process has long started its backend
    with pytest.raises(ValueError, match="before any JAX computation"):
        distributed.initialize("127.0.0.1:1234", 2, 0)


@pytest.mark.parametrize(
    "args, match",
    [
        ((5, 2, 2), r"process_id must be below process_count \(2\)"),
        ((-1,), "batch must be an integer >= 0"),
        ((4, 0, 0), "process_count must be an integer >= 1"),
    ],
)
def test_process_span_names_the_bad_argument(args, match):
    with pytest.raises(ValueError, match=match):
        distributed.process_span(*args)


@pytest.mark.parametrize(
    "argv, match",
    [
        (["robust", "montecarlo", "--coordinator", "127.0.0.1:1234"], "--coordinator applies only with --distributed"),
        (["tune", "--num-processes", "2"], "--num-processes applies only with --distributed"),
        (["robust", "basin", "--distributed", "--coordinator", "nohost"], "--coordinator: expected HOST:PORT"),
        (["robust", "basin", "--distributed", "--process-id", "-1"], "--process-id: must be an integer >= 0"),
        (
            ["tune", "--distributed", "--num-processes", "2", "--process-id", "2"],
            r"--process-id must be below --num-processes \(2\)",
        ),
        (["tune", "--diagnose", "--distributed"], "--distributed applies to tuning, not to --diagnose"),
        # The pytest process has long started JAX: a clear error, not JAX's RuntimeError.
        (
            [
                "robust",
                "montecarlo",
                "--distributed",
                "--coordinator",
                "127.0.0.1:1234",
                "--num-processes",
                "2",
                "--process-id",
                "0",
            ],
            "before any JAX computation",
        ),
    ],
)
def test_cli_distributed_flags_are_checked(argv, match, tmp_path):
    from bad_input_helpers import CLIExit, cli

    with pytest.raises(CLIExit, match=match) as e:
        cli(*argv, "--out", tmp_path / "out")
    assert e.value.code == 2
