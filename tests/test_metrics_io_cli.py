import contextlib
import io
import json

import jax.numpy as jnp
import numpy as np
import pytest

from pendjax import metrics
from pendjax import storage as pio
from pendjax.cli import main


def test_integral_metrics_against_closed_forms():
    ts = jnp.linspace(0.0, 2.0, 20001)
    e = jnp.exp(-ts)
    assert float(metrics.ise(ts, e)) == pytest.approx((1 - np.exp(-4)) / 2, rel=1e-7)
    assert float(metrics.iae(ts, -e)) == pytest.approx(1 - np.exp(-2), rel=1e-7)
    # ∫ t e^{-t} dt over [0, 2] = 1 - 3 e^{-2}
    assert float(metrics.itae(ts, e)) == pytest.approx(1 - 3 * np.exp(-2), rel=1e-7)


def test_total_variation_and_settling():
    u = jnp.array([[0.0], [1.0], [-1.0], [-1.0]])
    assert float(metrics.total_variation(u)) == 3.0
    ts = jnp.arange(6.0)
    assert float(metrics.settling_time(ts, jnp.array([5.0, 3.0, 0.5, 2.0, 0.1, 0.0]), 1.0)) == 4.0
    assert float(metrics.settling_time(ts, jnp.zeros(6), 1.0)) == 0.0
    assert float(metrics.settling_time(ts, jnp.array([0.0, 0, 0, 0, 0, 2.0]), 1.0)) == np.inf
    batch = jnp.stack([jnp.array([5.0, 3.0, 0.5, 2.0, 0.1, 0.0]), jnp.zeros(6)])
    np.testing.assert_array_equal(metrics.settling_time(ts, batch, 1.0), [4.0, 0.0])


def test_wrap_angle():
    np.testing.assert_allclose(
        metrics.wrap_angle(jnp.array([0.1, 2 * np.pi + 0.1, -2 * np.pi - 0.1])), [0.1, 0.1, -0.1], atol=1e-12
    )


def test_atomic_json_round_trip_and_errors(tmp_path):
    path = pio.save_json(tmp_path / "a" / "r.json", {"x": np.arange(3), "nan": float("nan"), "t": (1, 2)})
    assert pio.load_json(path) == {"x": [0, 1, 2], "nan": None, "t": [1, 2]}
    assert not list((tmp_path / "a").glob(".*tmp"))
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(ValueError, match="bad.json: not valid JSON"):
        pio.load_json(tmp_path / "bad.json")
    with pytest.raises(ValueError, match="no such file"):
        pio.load_json(tmp_path / "missing.json")


def test_cli_info_and_study_list():
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert main(["info"]) == 0
        assert main(["study", "list"]) == 0
    text = out.getvalue()
    assert "jax:" in text and "x64:" in text and "doc_000" in text


def test_cli_unknown_study_is_an_error():
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        assert main(["study", "run", "nope"]) == 2
    assert "unknown study 'nope'" in err.getvalue()


def test_cli_robust_basin_and_montecarlo(tmp_path):
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
        assert main(["robust", "basin", "--resolution", "8", "--duration", "1.0", "--out", str(tmp_path)]) == 0
        assert main(["robust", "montecarlo", "--n", "16", "--duration", "1.0", "--out", str(tmp_path)]) == 0
    basin = json.loads((tmp_path / "basin.json").read_text())
    assert 0 < basin["area_fraction"] < 1 and len(basin["success"]) == 8
    assert (tmp_path / "basin.png").stat().st_size > 5000
    mc = json.loads((tmp_path / "montecarlo.json").read_text())
    assert mc["n"] == 16 and 0 <= mc["success_rate"] <= 1
    assert (tmp_path / "montecarlo.png").stat().st_size > 5000


def test_every_subpackage_is_declared_for_non_editable_installs():
    """A package folder missing from pyproject's list installs fine in editable mode and breaks `pip install .`."""
    import tomllib
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    declared = set(tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {".".join(p.parent.relative_to(root).parts) for p in (root / "pendjax").rglob("__init__.py")}
    assert found <= declared, sorted(found - declared)
    assert "pendjax.studies" in declared


def test_compilation_cache_settings_and_reuse_across_processes(tmp_path, monkeypatch):
    """The cache folder follows PENDJAX_COMPILATION_CACHE (off, a folder, or the default); a second process
    compiling the same program finds it in the folder and adds nothing."""
    import os
    import subprocess
    import sys

    from pendjax import compilation_cache as cc

    monkeypatch.setenv("PENDJAX_COMPILATION_CACHE", "0")
    assert cc.cache_setting() is None and cc.enable_compilation_cache() is None
    monkeypatch.setenv("PENDJAX_COMPILATION_CACHE", str(tmp_path / "here"))
    assert cc.cache_setting() == tmp_path / "here"
    monkeypatch.setenv("PENDJAX_COMPILATION_CACHE", "")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cc.cache_setting() == tmp_path / "xdg" / "pendjax" / "jax"
    with pytest.raises(ValueError, match="min_compile_seconds"):
        cc.enable_compilation_cache(tmp_path, min_compile_seconds=-1)

    folder = tmp_path / "cache"
    program = (
        "import jax, jax.numpy as jnp, pendjax; pendjax.enable_compilation_cache(min_compile_seconds=0); "
        "f = jax.jit(lambda x: jnp.cumsum(jnp.sin(x) ** 2)); print(float(f(jnp.arange(97.0))[-1]))"
    )
    env = dict(os.environ, PENDJAX_COMPILATION_CACHE=str(folder), JAX_PLATFORMS="cpu")
    first = subprocess.run([sys.executable, "-c", program], env=env, capture_output=True, text=True, check=True)
    entries = sorted(p.name for p in folder.iterdir())
    assert entries, "the first process wrote nothing to the cache"
    second = subprocess.run([sys.executable, "-c", program], env=env, capture_output=True, text=True, check=True)
    assert second.stdout == first.stdout
    assert sorted(p.name for p in folder.iterdir()) == entries  # found, not compiled and written again
