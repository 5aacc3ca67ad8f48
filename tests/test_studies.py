"""Quick runs of the studies assert the studies' own claims."""

import contextlib
import io

import numpy as np

from pendjax import storage as pio


def _run(module, tmp_path):
    with contextlib.redirect_stdout(io.StringIO()):
        return module.main(["--quick", "--no-progress", "--out", str(tmp_path)])


def _outputs_are_complete(tmp_path, pngs, study):
    summary = pio.load_json(tmp_path / "summary.json")
    assert summary["study"] == study and summary["quick"] is True
    assert summary["metadata"]["x64"] is True and summary["metadata"]["jax"]
    assert summary["config"]
    assert "## Findings" in (tmp_path / "table.md").read_text()
    for name in pngs:
        assert (tmp_path / name).stat().st_size > 10_000, name
    from PIL import Image

    with Image.open(tmp_path / "classical_vs_tuned.gif") as gif:
        assert gif.n_frames > 1
    assert list((tmp_path / "trajectories").glob("*.npz"))
    return summary


def test_doc_000_study_reproduces_the_sweep_and_the_tuned_poles_beat_the_fixed_ones(tmp_path):
    from pendjax.studies import doc_000
    from pendjax.studies.common import beats

    r = _run(doc_000, tmp_path)
    ok = {k: v[0] for k, v in r["cells"].items()}
    settle = {k: v[1] for k, v in r["cells"].items()}
    # The document's findings in the linear region.
    assert not ok[(-1.0, "30°")]
    assert ok[(-10.0, "30°")] and ok[(-12.0, "30°")]
    assert settle[(-12.0, "30°")] < settle[(-10.0, "30°")]
    assert all(ok[(p, "5°")] for p in doc_000.POLES)
    # Pushes: 0.1 N is handled by all but -1; 2 N by at most one design (-10, just).
    assert [p for p in doc_000.POLES if not ok[(p, "push 0.1 N")]] == [-1.0]
    assert [p for p in doc_000.POLES if ok[(p, "push 2 N")]] in ([], [-10.0])
    # From the document's start the four poles stay equal; from a spread start, ordered, they stay apart.
    assert np.ptp([complex(p).real for p in r["tuning"]["tuned"][doc_000.WHOLE].physical["poles"]]) < 0.02
    assert np.ptp([complex(p).real for p in r["tuning"]["ordered"].physical["poles"]]) > 2.0
    # Each range's tuned poles beat the best of the document's fixed poles on held-out hard ITAE.
    for name, m in r["tuning"]["table"].items():
        fixed = [k for k in m if k.startswith("poles at")]
        best = min(fixed, key=lambda k: m[k]["objective_hard"])
        assert beats(m, f"tuned for {name}", best), (name, best)
    _outputs_are_complete(tmp_path, ["sweep_30deg.png", "hybrid_large_angles.png", "tuned_vs_fixed.png"], "doc_000")


def test_doc_002_study_tracking_table_tradeoff_and_tuned_smc(tmp_path):
    from pendjax.studies import doc_002
    from pendjax.studies.common import beats

    r = _run(doc_002, tmp_path)
    tr = r["tracking"]
    smc, fl = tr[("SMC ε = 0.7", "literal")], tr[("FL", "literal")]
    assert all(f > s for f, s in zip(fl, smc))  # the document's ranking is not reproduced (see the study)
    for got, doc in zip(smc, doc_002.DOC["SMC ε = 0.7"]):
        assert doc / 10 < got < 10 * doc
    assert all(v[0] < 1e-7 for k, v in tr.items() if k[1] == "with feedforward")
    to = r["tradeoff"]
    quiet = to["tv"] < 1e-2 * to["tv"][0]
    assert not quiet[0] and quiet[-1]  # chattering at the thinnest layer, none at the widest
    first = int(np.argmax(quiet))
    assert np.all(quiet[first:])
    assert to["settling_s"][-1] > to["settling_s"][first]  # a wider layer settles later
    assert beats(r["tuning"]["metrics"], "tuned", "SMC λ = 3, ε = 0.7 (document)")
    _outputs_are_complete(tmp_path, ["eps_tradeoff.png", "phase_portraits.png", "trajectories.png"], "doc_002")


def test_doc_003_study_gain_grid_tuned_swing_up_and_sampling(tmp_path):
    from pendjax.studies import doc_003

    r = _run(doc_003, tmp_path)
    rows = r["grid"]["rows"]
    assert all(row["holds"] for row in rows)
    assert doc_003._fewer_swings_with_n(rows)
    assert all(row["switches"] >= row["swings"] >= 1 for row in rows)
    m = r["tuning"]["metrics"]
    assert m["tuned"]["objective_hard"] < m["k = 50, n = 0.5 (fixed)"]["objective_hard"]  # less time outside ±20°
    cells = r["sampling"]["cells"]
    assert cells[(0.05, 10)]["holds"] and not cells[(0.01, 10)]["holds"] and cells[(0.01, 50)]["holds"]
    _outputs_are_complete(tmp_path, ["gain_grid.png", "handover.png"], "doc_003")


def test_doc_004_study_gains_observers_switching_and_tuned_poles(tmp_path):
    from pendjax.studies import doc_004
    from pendjax.studies.common import beats

    r = _run(doc_004, tmp_path)
    g = r["gains"]
    ours, doc = np.array(g["a = 69.94 (implied)"]["up"]), np.array(g["document"]["up"])
    np.testing.assert_allclose(ours[[0, 1, 3]], doc[[0, 1, 3]], rtol=1e-3)
    ob = r["observers"]
    assert ob[("full", "no friction")]["holds"] and ob[("decoupled", "no friction")]["holds"]
    assert ob[("decoupled", "with friction")]["holds"]
    wheel = {design: abs(ob[(design, "with friction")]["final_wheel_speed"]) for design in ("full", "decoupled")}
    assert wheel["full"] > 100 * wheel["decoupled"]
    assert r["switching"]["swing-up (unstable down K)"]["upright"] and r["switching"]["up/down switching"]["hanging"]
    assert beats(r["tuning"]["metrics"], "tuned", "document K")
    summary = _outputs_are_complete(tmp_path, ["observers.png", "swing_up.png", "tuned_vs_document.png"], "doc_004")
    assert isinstance(summary["tuned"]["poles"][-1], dict)  # complex poles as {"real", "imag"}
    assert r["tuning"]["metrics"]["tuned from two pairs"]["finite"]
    assert sum(isinstance(p, dict) for p in summary["tuned_two_pairs"]["poles"]) == 4  # two complex pairs


def test_lqr_plants_study_tuned_weights_beat_hand_picked_ones(tmp_path):
    from pendjax.studies import lqr_plants
    from pendjax.studies.common import beats

    r = _run(lqr_plants, tmp_path)
    for name, v in r["plants"].items():
        assert beats(v["nominal"], "tuned", "Bryson's rule (start)"), name  # descent improved on its start
        assert set(v["perturbed"]) == set(v["nominal"])
    # On 000 even the 12 quick steps beat the identity weights (004 needs the full run's 80).
    assert beats(r["plants"]["000"]["nominal"], "tuned", "Q = I, R = 1")
    summary = pio.load_json(tmp_path / "summary.json")
    assert summary["metadata"]["x64"] is True
    assert (tmp_path / "lqr_across_plants.png").stat().st_size > 10_000


def test_double_pendulum_study_tuned_weights_beat_brysons_rule(tmp_path):
    """Quick run (40 steps of 16 states): the tuned weights beat their start (Bryson's rule) and Q = I on
    held-out hard ITAE with every held-out start caught; beating the placed poles too takes the full run's
    200 steps (README)."""
    from pendjax.studies import double_pendulum
    from pendjax.studies.common import beats

    r = _run(double_pendulum, tmp_path)
    m = r["metrics"]
    assert beats(m, "tuned", "Bryson's rule (start)") and beats(m, "tuned", "Q = I, R = 1")
    assert m["tuned"]["success_rate"] == 1.0 and m["tuned"]["time_saturated"] > 0  # the limit is reached
    np.testing.assert_allclose(sorted(np.abs(r["open_loop_poles"]))[-2:], [10.388, 10.388], rtol=1e-4)
    _outputs_are_complete(tmp_path, ["double_pendulum.png"], "double_pendulum")


def test_neural_policy_study_trains_an_mlp_through_tune(tmp_path):
    """A plain-JAX MLP with a linear skip path trains through the same engine and is judged hard beside
    the tuned LQR (which one wins is the study's finding, not asserted here)."""
    from pendjax.studies import neural_policy
    from pendjax.studies.common import beats

    r = _run(neural_policy, tmp_path)
    m = r["metrics"]
    assert beats(m, "MLP policy", "LQR Q = I (both starts)")  # it learned something on held-out states
    assert r["n_params"] > 300 and set(m) >= {"MLP policy", "LQR tuned"}
    summary = _outputs_are_complete(tmp_path, ["neural_vs_lqr.png", "loss.png"], "neural_policy")
    assert any("MLP policy" in f for f in summary["findings"])


def test_swing_up_study_pipeline_and_the_documents_claims(tmp_path):
    """Quick run: every part at a few rollouts (the tuning's claims are the full run's, in the README); the
    document's hybrid still whirls from 90° and 150° and survives the 2 N push, as in doc_000."""
    from pendjax.studies import swing_up

    r = _run(swing_up, tmp_path)
    doc = r["document_cases"]["document hybrid (poles -10)"]
    assert not doc["90°"] and not doc["150°"] and doc["push 0.1 N"]
    assert set(r["methods"]) == {"zeroth order", "search"}
    assert all(v["rollouts"] > 0 for v in r["methods"].values())
    assert r["diagnosis"].verdicts and r["diagnosis"].horizons[0]["horizon"] == 2.0
    for which in ("003", "004"):
        assert set(r["other"][which]["table"]) >= {"tuned"}
    _outputs_are_complete(tmp_path, ["diagnosis.png", "swing_up_000.png"], "swing_up")


def test_every_study_is_listed_and_loads():
    from pendjax.studies import STUDIES, load

    assert {
        "doc_000",
        "doc_002",
        "doc_003",
        "doc_004",
        "lqr_plants",
        "robustness",
        "double_pendulum",
        "neural_policy",
        "swing_up",
    } <= set(STUDIES)
    for name in STUDIES:
        assert callable(load(name).main)


def test_bench_quick_runs_and_agrees_with_the_plain_baseline(tmp_path):
    from pendjax.studies import bench_rollout

    with contextlib.redirect_stdout(io.StringIO()):
        result = bench_rollout.main(["--quick", "--out", str(tmp_path / "b.json"), "--repeats", "1"])
    for key, diff in result["checks"].items():
        assert diff < (1e-12 if "float64" in key else 1e-4), key
    impls = {r["impl"] for r in result["rows"]}
    assert {
        "pendjax",
        "pendjax, layout='vmap'",
        "pendjax, fast trig off",
        "pendjax inside the user's jit",
        "plain jit+vmap",
        "numpy vectorised",
        "python-control input_output_response",
    } <= impls
    assert all(np.isfinite(r["state_steps_per_s"]) and r["state_steps_per_s"] > 0 for r in result["rows"])
    mem = {(g["layout"], g["checkpoint"]): g["grad_temp_bytes"] for g in result["gradients"]}
    assert mem[("auto", True)] < mem[("auto", False)]  # checkpointing trades compute for memory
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
        r = robustness.main(["--quick", "--no-progress", "--out", str(tmp_path)])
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
