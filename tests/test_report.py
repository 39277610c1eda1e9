"""report.html: self-contained, and displayed by a real headless browser (Chromium)."""

import os
import re
import shutil
import subprocess

import pytest

from idmpc.cli import main
from idmpc.report import render_report

BROWSER = os.environ.get("IDMPC_CHROMIUM") or shutil.which("chromium") or shutil.which("chromium-browser")


def test_report_is_self_contained_and_escapes_its_text():
    page = render_report({"scenario": {"name": "x<y", "description": "a & b"}, "status": "completed",
                          "notes": ["<script>alert(1)</script>"], "values": {"v": list(range(100))}})
    assert "x&lt;y" in page and "a &amp; b" in page and "&lt;script&gt;alert(1)" in page
    assert "array 100, range [0, 99]" in page
    assert not re.search(r"""(src|href)=["']https?:""", page)   # nothing fetched from elsewhere


def _browser(path, *args):
    return subprocess.run([BROWSER, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
                           *args, path.as_uri()], capture_output=True, text=True, timeout=3600)


@pytest.mark.skipif(BROWSER is None, reason="no Chromium on this machine (.ci/run installs Debian's "
                    "chromium package; set IDMPC_CHROMIUM to another binary)")
def test_design_and_mpc_reports_render_in_headless_chromium(tmp_path):
    design, mpc = tmp_path / "design", tmp_path / "mpc"
    assert main(["design", "fir-p-stationary", "--mc", "30", "--out", str(design)]) == 0
    assert main(["mpc", "pendulum-balance", "--steps", "60", "--no-animation", "--out", str(mpc)]) == 0
    for folder, n_figures in ((design, 3), (mpc, 1)):
        page = folder / "report.html"
        assert page.is_file()
        dom = _browser(page, "--virtual-time-budget=10000", "--dump-dom")
        assert dom.returncode == 0, dom.stderr[-2000:]
        body = re.search(r"<body[^>]*>", dom.stdout).group(0)
        # every embedded figure decoded, no script error
        assert f'data-images="{n_figures}/{n_figures}"' in body, body
        assert 'data-errors="0"' in body, body
        assert "Uncaught" not in dom.stderr
        for width in (390, 1280):   # a phone and a laptop
            shot = folder / f"report-{width}.png"
            run = _browser(page, f"--window-size={width},2400", f"--screenshot={shot}")
            assert run.returncode == 0 and shot.stat().st_size > 10_000
            assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_animation_draws_every_builtin_plant(tmp_path):
    """The GIF of a run: one per built-in plant (the pendulum with its wheel, the arm, the
    cart-pole with its cart), frames of the plant moving."""
    import numpy as np
    from PIL import Image

    from idmpc import mpc_plots
    from idmpc.plants import get_plant
    from idmpc.sim.nonlinear import MPCRun

    for name, x0, dx in (("reaction_wheel_pendulum", [np.pi - 0.3, 0, 0, 0], [0.01, 0, 0.5, 0]),
                         ("two_link_arm", [0.0, 0, 1.0, 0], [0.02, 0, -0.01, 0]),
                         ("cart_pole", [0.0, 0, 0.2, 0], [0.05, 0, 0.03, 0])):
        plant = get_plant(name)
        k = np.arange(16)[:, None]
        x = np.asarray(x0, float) + k * np.asarray(dx, float)
        run = MPCRun(t=0.05 * k[:, 0], x=x, u=np.zeros((15, plant.m)), step_seconds=np.zeros(15),
                     closed_loop_cost=0.0, qp_failures=0, max_constraint_violation=0.0)
        path = mpc_plots.animation(tmp_path / f"{name}.gif", plant, run, target=x0, fps=20)
        assert path is not None
        with Image.open(path) as gif:
            assert gif.n_frames > 3
            gif.seek(0)
            first = np.asarray(gif.convert("L"), float)
            gif.seek(gif.n_frames - 1)
            last = np.asarray(gif.convert("L"), float)
        assert np.abs(first - last).mean() > 0.05   # the drawing moves
