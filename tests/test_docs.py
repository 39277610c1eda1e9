"""The documentation site builds without a warning, and the API's examples run."""

import doctest
import importlib.util
import inspect
import subprocess
import sys
from pathlib import Path

import pytest

import idmpc

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.skipif(importlib.util.find_spec("mkdocs") is None or importlib.util.find_spec("mkdocstrings") is None,
                    reason="mkdocs is not installed (pip install '.[docs]')")
def test_mkdocs_site_builds_strict(tmp_path):
    run = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-f", str(ROOT / "mkdocs.yml"),
                          "-d", str(tmp_path / "site")], capture_output=True, text=True, timeout=3600,
                         env={**__import__("os").environ, "NO_MKDOCS_2_WARNING": "1"})
    assert run.returncode == 0, run.stderr[-3000:]
    api = (tmp_path / "site" / "api" / "index.html").read_text()
    for name in ("design_input", "design_plant_experiment", "make_controller", "identify_plant"):
        assert name in api


def test_every_example_in_the_public_api_runs():
    """Docstring Examples of the public names run as doctests (numbers as printed)."""
    finder, runner = doctest.DocTestFinder(), doctest.DocTestRunner(optionflags=doctest.ELLIPSIS
                                                                     | doctest.NORMALIZE_WHITESPACE)
    ran = 0
    for name in idmpc.__all__:
        obj = getattr(idmpc, name)
        if not (inspect.isfunction(obj) or inspect.isclass(obj)):
            continue
        for test in finder.find(obj, name, globs={"idmpc": idmpc, "np": __import__("numpy")}):
            if test.examples:
                runner.run(test)
                ran += 1
    result = runner.summarize(verbose=False)
    assert result.failed == 0
    assert ran >= 10
