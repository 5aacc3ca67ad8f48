"""The README's examples run, and print what the README says they print."""

import contextlib
import io
import re
import shlex
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"


def _examples():
    text = README.read_text()
    found = re.findall(r"<!-- example: (\w+) -->\n```(\w+)\n(.*?)```", text, flags=re.S)
    return {name: (lang, code) for name, lang, code in found}


def test_readme_has_the_three_examples():
    assert set(_examples()) == {"study", "robustness", "differentiate"}


def _run_python(code):
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(code, str(README), "exec"), {"__name__": "__readme__"})
    return out.getvalue()


def test_robustness_example_prints_what_the_readme_says():
    _, code = _examples()["robustness"]
    printed = _run_python(code).strip()
    claimed = re.search(r"prints `(upright after 3 s: [^`]+)`", README.read_text()).group(1)
    assert printed == claimed


def test_differentiate_example_gives_finite_nonzero_gradients():
    _, code = _examples()["differentiate"]
    printed = _run_python(code)
    dm = float(re.search(r"d cost/dm = ([-\d.e+]+)", printed).group(1))
    assert dm != 0.0


def test_study_example_runs_through_the_cli(tmp_path, monkeypatch):
    from pendjax.cli import main

    lang, code = _examples()["study"]
    assert lang == "bash"
    argv = shlex.split(code.strip())
    assert argv[:3] == ["pendjax", "study", "run"]
    argv = [a if a != "results/quick_sweep" else str(tmp_path / "quick") for a in argv]
    with contextlib.redirect_stdout(io.StringIO()):
        assert main(argv[1:]) == 0
    assert (tmp_path / "quick" / "table.md").exists()
    assert (tmp_path / "quick" / "summary.json").exists()
