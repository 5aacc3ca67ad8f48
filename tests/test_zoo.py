"""The plant zoo's quick run: the default tuning is never worse than its start, on shipped and users' plants."""

import math
import sys
from pathlib import Path

import numpy as np
import pytest

TESTS = Path(__file__).resolve().parent
sys.path.insert(0, str(TESTS))
from pendjax.studies import zoo  # noqa: E402
from zoo_user_plants import zoo_entries  # noqa: E402

pytestmark = pytest.mark.xdist_group("zoo")


@pytest.fixture(scope="module")
def quick():
    """The quick study on one shipped plant (000) and one user plant (gym's CartPole), LQR from Q = I, R = 1.

    (The quick study's second shipped plant, the QUBE preset, is left out, and the user plant is the one
    that compiles fastest, to keep this near a minute: each row compiles its own programs, 15 to 30 s on
    the 2-core machine.)
    """
    return zoo.run(quick=True, progress=False, extra=zoo_entries()[1:2], shipped=("000 cart-rod",))


def test_quick_zoo_is_never_worse_than_the_start(quick):
    rows = quick["rows"]
    names = [e.name for e in quick["entries"]]
    assert names == ["000 cart-rod", "gym CartPole (tests)"]
    assert [(r["entry"], r["family"]) for r in rows] == [(n, f) for n in names for f in zoo.QUICK_FAMILIES]
    for r in rows:
        assert "error" not in r, r.get("traceback")
        t, s = r["metrics"]["tuned"], r["metrics"]["start"]
        # The study's claim: held-out success no lower, and at equal success an objective no higher.
        assert t["success_rate"] >= s["success_rate"], r["entry"]
        if t["success_rate"] == s["success_rate"]:
            assert t["objective_hard"] <= s["objective_hard"] * (1 + zoo.WORSE_RTOL), r["entry"]
        assert r["vs_start"] != "WORSE" and "WORSE" not in r["verdict"]
        if not r["improved"]:
            assert r["verdict"].startswith("no better design found: start returned")
            assert t == s
        assert set(r["beats"]) == {zoo.BRYSON, *next(e for e in quick["entries"] if e.name == r["entry"]).hand_picked}
        assert isinstance(r["events"], list) and r["wall_s"] > 0
    # The 000 row is judged against the document's poles as well as Bryson's rule.
    assert "poles at -10 (document)" in rows[0]["metrics"]


def test_quick_zoo_table_and_figure(quick, tmp_path):
    text = zoo.table(quick)
    body = [line for line in text.splitlines()[2:] if line.startswith("|")]
    assert len(body) == len(quick["entries"]) * len(quick["families"])
    for line, r in zip(body, quick["rows"]):
        assert line.startswith(f"| {r['entry']} | {r['family']} |")
    assert zoo.findings(quick)
    assert zoo.figure(quick, tmp_path).stat().st_size > 10_000


def test_pole_start_is_real_stable_distinct_and_accepted():
    import pendjax as pj
    from pendjax.tune import PolePlacementFamily

    plant = pj.preset("000")  # LQR's poles there: -1.0, a complex pair of modulus 3.12, -886
    poles = zoo.pole_start(plant)
    assert all(p < 0 for p in poles) and poles == sorted(poles, reverse=True)
    assert all(abs(b) >= 1.01 * abs(a) * (1 - 1e-12) for a, b in zip(poles, poles[1:]))  # 1 % apart
    assert math.isclose(poles[2], 1.01 * poles[1])  # the pair, nudged
    fam = PolePlacementFamily(plant, limit=pj.SoftplusClip(1.0))
    got = np.sort(np.asarray(fam.physical(fam.init(poles=poles))["poles"], dtype=float))
    assert np.allclose(got, np.sort(poles))


def test_bryson_is_derived_from_the_box():
    (e,) = zoo.shipped_entries(["000 cart-rod"])  # x, θ ±30°
    w = zoo.bryson(e)
    th = math.radians(30.0)
    assert np.allclose(w["Q_diag"], [1 / 0.5**2, 1 / (2 * th) ** 2, 1 / 5.0**2, 1 / (20 * th) ** 2])
    assert w["R_diag"] == [1 / 0.45**2]


def test_with_loads_entries_from_a_file_or_a_module(monkeypatch):
    by_file = zoo.load_entries(str(TESTS / "zoo_user_plants.py") + ":zoo_entries")
    assert [e.name for e in by_file] == [e.name for e in zoo_entries()]
    monkeypatch.syspath_prepend(str(TESTS))
    assert len(zoo.load_entries("zoo_user_plants:zoo_entries")) == 3
    for bad, words in (
        ("zoo_user_plants", "MODULE:FUNCTION"),
        ("no_such_module_zz:f", "cannot import"),
        ("zoo_user_plants:nothing", "no function"),
        ("missing/file.py:f", "no such file"),
    ):
        with pytest.raises(ValueError, match=words):
            zoo.load_entries(bad)
