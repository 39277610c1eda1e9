"""The example scripts run and say what they promise."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def _run(name: str) -> str:
    out = subprocess.run([sys.executable, str(EXAMPLES / name)], capture_output=True, text=True,
                         timeout=3600, check=True)
    return out.stdout


def test_fir_p_control_example_reproduces_the_oracle():
    out = _run("design_fir_p_control.py")
    ratio = float(re.search(r"ratio ([0-9.]+)", out).group(1))
    assert ratio == pytest.approx(3.0, abs=1e-3)
    assert float(re.search(r"std ([0-9.e-]+)", out).group(1)) < 1e-6  # a DC level


def test_swingup_example_catches_the_pendulum():
    out = _run("swingup.py")
    assert float(re.search(r"\|θp − π\| = ([0-9.e+-]+)", out).group(1)) < 1e-3


# 33 s: out of the CI suite; the steps it walks (signal design --from, identify --data, check)
# are tested through the CLI in test_roundtrip.py
@pytest.mark.slow
def test_design_to_experiment_example_walks_the_loop(tmp_path):
    out = subprocess.run([sys.executable, str(EXAMPLES / "design_to_experiment.py"), str(tmp_path)],
                         capture_output=True, text=True, timeout=3600, check=True).stdout
    assert re.search(r"verdict (yes|no): P\(V_app ≤ 1/γ\) = [0-9.]+", out)
    for f in ("design/result.json", "input.csv", "rig.csv", "identify/model.json", "identify/residuals.png",
              "check/check.png"):
        assert (tmp_path / f).exists(), f


def test_readme_python_blocks_run():
    """The README's library examples run as written (the documented entry points exist)."""
    import re

    text = (EXAMPLES.parent / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    assert len(blocks) >= 2
    namespace = {}
    for block in blocks:
        exec(compile(block, "README.md", "exec"), namespace)
    run = namespace["run"]
    import numpy as np

    upright_error = (run.x[-1, 0] - np.pi + np.pi) % (2 * np.pi) - np.pi   # wrapped
    assert run.status == "completed" and abs(upright_error) < 1e-3      # the swing-up caught it


def test_documentation_links_stay_in_the_repository():
    """Every relative link of README.md and docs/ names a file that exists in the repository,
    and no docstring cites a document outside it."""
    root = EXAMPLES.parent
    pages = [root / "README.md", *sorted((root / "docs").rglob("*.md"))]
    missing = []
    for page in pages:
        for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", page.read_text()):
            if "://" in target or target.startswith("mailto:"):
                continue
            if not (page.parent / target).resolve().exists():
                missing.append(f"{page.relative_to(root)} → {target}")
    assert not missing, missing
    outside = [str(p.relative_to(root)) for p in (root / "src").rglob("*.py")
               if re.search(r"THEORY\.md|PLANTS\.md|\.\./shared", p.read_text())]
    assert not outside, outside


def test_quadtank_example_finds_the_order_and_the_right_half_plane_zero(tmp_path):
    out = subprocess.run([sys.executable, str(EXAMPLES / "quadtank_identification.py"), str(tmp_path)],
                         capture_output=True, text=True, timeout=3600, check=True).stdout
    assert "subspace order 4" in out
    true_zero = float(re.search(r"true non-minimum-phase zero \|z\| = ([0-9.]+)", out).group(1))
    assert true_zero > 1
    for label in ("black box", "grey box"):
        line = next(ln for ln in out.splitlines() if ln.startswith(label))
        fits = [float(f) for f in re.findall(r"([0-9.]+) %", line)]
        zeros = [float(z) for z in line.split("|zeros|")[1].split(",")]
        assert min(fits) > 90, line
        assert abs(max(zeros) - true_zero) < 0.01, line       # outside the unit circle, where it is
    assert (tmp_path / "estimation.csv").exists() and (tmp_path / "validation.csv").exists()
