"""Quick runs of the studies assert the studies' own claims."""

import contextlib
import io

import numpy as np

from pendjax import io as pio


def test_pole_sweep_000_reproduces_the_documents_findings(tmp_path):
    from pendjax.studies import pole_sweep_000

    with contextlib.redirect_stdout(io.StringIO()):
        result = pole_sweep_000.main(["--quick", "--out", str(tmp_path)])
    ok = {(r["pole"], r["theta0_deg"]): r["success"] for r in result["rows"]}
    settle = {(r["pole"], r["theta0_deg"]): r["settling_s"] for r in result["rows"]}
    # Document 000: -1 fails from 30°; -10 and -12 succeed; -12 is the best of them at 30°.
    assert not ok[(-1.0, 30.0)]
    assert ok[(-10.0, 30.0)] and ok[(-12.0, 30.0)]
    assert settle[(-12.0, 30.0)] < settle[(-10.0, 30.0)]
    # Every pole set holds from 5°, and faster poles settle faster there up to -15.
    assert all(ok[(p, 5.0)] for p in pole_sweep_000.POLES)
    s5 = [settle[(p, 5.0)] for p in (-1.0, -5.0, -10.0, -12.0, -15.0)]
    assert all(b < a for a, b in zip(s5, s5[1:]))
    summary = pio.load_json(tmp_path / "summary.json")
    assert summary["metadata"]["x64"] is True
    assert summary["config"]["u_max_N"] == 0.45
    for deg in (5, 30):
        assert (tmp_path / f"pole_sweep_000_{deg}deg.png").stat().st_size > 10_000


def test_bench_quick_runs_and_agrees_with_the_plain_baseline(tmp_path):
    from pendjax.studies import bench_rollout

    with contextlib.redirect_stdout(io.StringIO()):
        result = bench_rollout.main(["--quick", "--out", str(tmp_path / "b.json"), "--repeats", "1"])
    for key, diff in result["checks"].items():
        assert diff < (1e-12 if "float64" in key else 1e-4), key
    impls = {r["impl"] for r in result["rows"]}
    assert {"pendjax", "plain jit+vmap", "numpy vectorised", "python-control input_output_response"} <= impls
    assert all(np.isfinite(r["state_steps_per_s"]) and r["state_steps_per_s"] > 0 for r in result["rows"])
    mem = {g["checkpoint"]: g["grad_temp_bytes"] for g in result["gradients"]}
    assert mem[True] < mem[False]  # checkpointing trades compute for memory
    assert pio.load_json(tmp_path / "b.json")["benchmark"] == "rollout"


def test_bench_design_quick_agrees_with_python_control(tmp_path):
    from pendjax.studies import bench_design

    with contextlib.redirect_stdout(io.StringIO()):
        res = bench_design.main(["--quick", "--out", str(tmp_path / "d.json")])
    assert res["max_rel_diff_K_vs_control"] < 1e-8
    assert res["max_rel_diff_grad_vs_fd"] < 1e-5
    assert pio.load_json(tmp_path / "d.json")["benchmark"] == "design"


def test_bench_tune_smoke(tmp_path):
    from pendjax.studies import bench_tune

    with contextlib.redirect_stdout(io.StringIO()):
        res = bench_tune.main(["--batch", "8", "--steps", "1", "--horizon", "0.1", "--out", str(tmp_path / "t.json")])
    rows = res["rows"]
    assert rows["checkpoint"]["temp_bytes"] < rows["no_checkpoint"]["temp_bytes"]
    assert pio.load_json(tmp_path / "t.json")["benchmark"] == "tune"


def test_robustness_study_quick_claims(tmp_path):
    from pendjax.studies import robustness

    with contextlib.redirect_stdout(io.StringIO()):
        r = robustness.main(["--quick", "--out", str(tmp_path)])
    push = r["push"]
    poles = list(robustness.__dict__.get("POLES", [])) or [-1.0, -5.0, -10.0, -12.0, -15.0, -18.0, -20.0]
    assert np.all(push.bracketed)
    assert push.survives[0] < 0.1  # -1 fails the 0.1 N push
    assert poles[int(np.argmax(push.survives))] == -10.0  # -10 is the most robust, as in the document
    assert np.sum(push.survives >= 2.0 * 1.02) == 0  # nothing survives 2 N by more than 2 %
    t = r["table_004"]
    assert t["state feedback"]["constant"] > t["observer (full)"]["constant"]
    assert 0.1 < r["basin"].area_fraction < 0.9
    assert (tmp_path / "basin_000.png").stat().st_size > 10_000
