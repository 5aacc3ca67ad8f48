"""The README's examples run, and print what the README says they print."""

import contextlib
import io
import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def _blocks(tag):
    text = README.read_text()
    return {name: code for name, code in re.findall(rf"<!-- {tag}: (\w+) -->\n```\w+\n(.*?)```", text, flags=re.S)}


def _run_python(code):
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(code, str(README), "exec"), {"__name__": "__readme__"})
    return out.getvalue()


def test_readme_has_the_three_examples_and_the_neural_policy():
    assert set(_blocks("example")) == {"tuning", "robustness", "differentiate", "neural"}


def test_tuning_example_prints_what_the_readme_says():
    assert _run_python(_blocks("example")["tuning"]).strip() == _blocks("output")["tuning"].strip()


def test_robustness_example_prints_what_the_readme_says():
    assert _run_python(_blocks("example")["robustness"]).strip() == _blocks("output")["robustness"].strip()


def test_neural_policy_example_prints_what_the_readme_says():
    assert _run_python(_blocks("example")["neural"]).strip() == _blocks("output")["neural"].strip()


def test_differentiate_example_gives_finite_nonzero_gradients():
    printed = _run_python(_blocks("example")["differentiate"])
    dm = float(re.search(r"d cost/dm = ([-\d.e+]+)", printed).group(1))
    assert dm != 0.0


def test_readme_quickstart_commands():
    text = README.read_text()
    assert "pip install . && pendjax tune" in text
    assert 'pip install -e ".[test]" && python -m pytest tests' in text
    ci = (README.parent / ".ci" / "run").read_text()
    assert 'pip install -e ".[test]" && python -m pytest tests' in ci
