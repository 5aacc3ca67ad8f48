"""The gradient diagnosis flags what is wrong and passes what is not."""

import dataclasses
import functools

import jax
import numpy as np
import pytest

from pendjax.actuators import SoftplusClip
from pendjax.storage import to_jsonable
from pendjax.tune import DEFAULT_TUNE, PolePlacementFamily, TuneConfig, diagnose

# One worker for the file, so that the cached diagnosis is computed once.
pytestmark = pytest.mark.xdist_group("diagnose")
# One horizon and no sharpness sweep: every extra horizon or sharpness is another compiled program.
QUICK = dict(draws=3, horizons=[0.25], sharpness=[])


def _problem(poles=(-3.0, -4.0, -5.0, -6.0)):
    return TuneConfig.from_dict(
        dict(DEFAULT_TUNE, family="poles", init={"poles": list(poles)}, batch=6, test_batch=6, horizon=0.25)
    ).problem()


@functools.cache
def _healthy():
    return diagnose(_problem(), **QUICK)


@dataclasses.dataclass(frozen=True)
class CutPoles(PolePlacementFamily):
    """Pole placement with the gradient of two poles cut (as a stray stop_gradient would)."""

    def gain(self, params):
        theta = params["theta"]
        return super().gain({"theta": theta.at[:2].set(jax.lax.stop_gradient(theta[:2]))})


def test_a_healthy_gradient_passes():
    d = _healthy()
    assert d.fd_error < 1e-5 and d.fd_settled
    assert any(v.startswith("healthy") for v in d.verdicts), d.verdicts
    assert not d.equal_pairs and not d.dead


def test_a_cut_gradient_is_flagged_against_finite_differences():
    problem = _problem()
    broken = dataclasses.replace(problem, family=CutPoles(problem.plant, limit=SoftplusClip(0.45)))
    d = diagnose(broken, **QUICK)
    assert d.fd_error > 0.1 and d.fd_settled
    assert any("does NOT match finite differences" in v for v in d.verdicts), d.verdicts
    # The cut parameters are exactly where analytic and finite differences part.
    np.testing.assert_array_equal(d.gradient[:2], 0.0)
    assert np.all(np.abs(d.finite_difference[:2]) > 0)
    np.testing.assert_allclose(d.gradient[2:], d.finite_difference[2:], rtol=1e-4)


def test_symmetric_poles_are_flagged_and_the_ordered_parametrisation_leaves_them():
    same = _problem(poles=(-10.0,) * 4)
    d = diagnose(same, **QUICK)
    assert any("theta[0], theta[1], theta[2], theta[3] get the same gradient" in v for v in d.verdicts), d.verdicts
    fam = PolePlacementFamily(same.plant, limit=SoftplusClip(0.45), pole_kind="ordered")
    spread = dataclasses.replace(same, family=fam, start=fam.init(poles=[-9.7, -9.9, -10.1, -10.3]))
    assert not diagnose(spread, **QUICK).equal_pairs


def test_diagnosis_reports_are_serialisable_and_readable():
    d = _healthy()
    payload = to_jsonable(d.to_dict())
    assert payload["horizons"][0]["horizon"] == 0.25 and len(payload["draws"]) == 3
    assert payload["names"] == ["theta[0]", "theta[1]", "theta[2]", "theta[3]"]
    assert "| horizon [s] |" in d.text()


def test_pendjax_tune_diagnose_writes_the_report(tmp_path, capsys):
    from pendjax.cli import main

    argv = [
        "tune",
        "--diagnose",
        "--set",
        'family="poles"',
        "--set",
        'init={"poles": [-10, -10, -10, -10]}',
        "--set",
        "horizon=0.25",
        "--set",
        "batch=6",
        "--draws",
        "3",
        "--horizons",
        "0.25",
        "--sharpness",
        "",
        "--out",
        str(tmp_path),
    ]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "same gradient in every draw" in printed
    for name in ("diagnosis.json", "diagnosis.md", "diagnosis.png"):
        assert (tmp_path / name).stat().st_size > 100
    assert main(["tune", "--diagnose", "--horizons", "0,1", "--out", str(tmp_path / "x")]) == 2
    assert "--horizons: values must be positive" in capsys.readouterr().err
