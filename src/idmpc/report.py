"""report.html: one self-contained page per run (design or MPC), readable on a phone and a laptop.

The page holds the headline numbers, every figure the run wrote (PNG embedded as data URIs;
an animation GIF too), the run's result.json rendered as tables (long arrays summarized by
their shape and range), and its provenance. Nothing is fetched from elsewhere: the file
can be mailed or archived alone. A few lines of script record, once the page has loaded,
how many images decoded and any script error in the body's data attributes
(``data-images``, ``data-errors``), so a headless browser can check the page.
"""

from __future__ import annotations

import base64
import html
import json
import math
from pathlib import Path

import numpy as np

from idmpc.io import atomic_write_text, to_jsonable

__all__ = ["render_report", "write_report"]

_CSS = """
:root { color-scheme: light; --fg: #1d232a; --muted: #5b6670; --line: #d9dee3; --accent: #0b5cad; }
* { box-sizing: border-box; }
body { margin: 0; font: 15px/1.5 system-ui, -apple-system, "Segoe UI", Roboto, sans-serif; color: var(--fg); }
main { max-width: 1100px; margin: 0 auto; padding: 16px; }
h1 { font-size: 1.45rem; margin: 0.2rem 0 0.3rem; }
h2 { font-size: 1.15rem; margin: 1.6rem 0 0.5rem; border-bottom: 1px solid var(--line);
     padding-bottom: 0.2rem; }
h3 { font-size: 1rem; margin: 1rem 0 0.3rem; color: var(--muted); }
p.lead { color: var(--muted); margin-top: 0; }
.cards { display: grid; grid-template-columns: repeat(auto-fit, minmax(180px, 1fr)); gap: 10px; }
.card { border: 1px solid var(--line); border-radius: 8px; padding: 10px 12px; }
.card .k { font-size: 0.8rem; color: var(--muted); }
.card .v { font-size: 1.15rem; font-weight: 600; overflow-wrap: anywhere; }
figure { margin: 0.8rem 0; }
figure img { display: block; width: 100%; height: auto; border: 1px solid var(--line); border-radius: 6px; }
figcaption { font-size: 0.85rem; color: var(--muted); }
.scroll { overflow-x: auto; -webkit-overflow-scrolling: touch; }
table { border-collapse: collapse; font-size: 0.88rem; min-width: 60%; }
td, th { border-bottom: 1px solid var(--line); padding: 3px 8px; text-align: left; vertical-align: top; }
th { white-space: nowrap; color: var(--muted); font-weight: 500; }
td { font-variant-numeric: tabular-nums; overflow-wrap: anywhere; }
ul.notes li { margin-bottom: 0.3rem; }
@media (min-width: 900px) { .figs { display: grid; grid-template-columns: 1fr 1fr; gap: 12px; } }
"""

_SCRIPT = """
window.__errors = [];
window.addEventListener('error', function (e) { window.__errors.push(String(e.message || e.type)); }, true);
window.addEventListener('load', function () {
  var imgs = document.images, ok = 0;
  for (var i = 0; i < imgs.length; i++) { if (imgs[i].complete && imgs[i].naturalWidth > 0) ok++; }
  document.body.setAttribute('data-images', ok + '/' + imgs.length);
  document.body.setAttribute('data-errors', String(window.__errors.length));
});
"""


def _fmt(v) -> str:
    """A number or short value for a table cell."""
    if v is None:
        return "—"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int | np.integer):
        return str(int(v))
    if isinstance(v, float | np.floating):
        v = float(v)
        if math.isnan(v):
            return "NaN"
        if math.isinf(v):
            return "∞" if v > 0 else "−∞"
        return f"{v:.6g}"
    return html.escape(str(v))


def _array_summary(a) -> str | None:
    """Arrays of numbers: short ones in full, long ones by shape and range."""
    try:
        arr = np.asarray(a, dtype=float)
    except (TypeError, ValueError):
        return None
    if arr.size <= 12:
        return html.escape(np.array2string(arr, precision=6, separator=", ", max_line_width=90))
    finite = arr[np.isfinite(arr)]
    rng = f", range [{finite.min():.4g}, {finite.max():.4g}]" if finite.size else ""
    return f"array {'×'.join(map(str, arr.shape))}{rng}"


def _table(d: dict, depth: int = 0) -> str:
    rows = []
    for key, val in d.items():
        if isinstance(val, dict):
            if not val:
                cell = "—"
            elif depth < 2:
                cell = _table(val, depth + 1)
            else:
                cell = html.escape(", ".join(map(str, val)))
        elif isinstance(val, list | tuple | np.ndarray):
            if len(val) and all(isinstance(x, dict) for x in val):
                cell = "".join(_table(x, depth + 1) for x in val[:20])
                if len(val) > 20:
                    cell += f"<p>… {len(val) - 20} more</p>"
            elif len(val) and all(isinstance(x, str) for x in val):
                cell = html.escape(", ".join(val))
            else:
                cell = _array_summary(val) or html.escape(str(val)[:300])
        else:
            cell = _fmt(val)
        rows.append(f"<tr><th>{html.escape(str(key))}</th><td>{cell}</td></tr>")
    return f'<div class="scroll"><table>{"".join(rows)}</table></div>'


def _get(d: dict, path: str):
    node = d
    for part in path.split("."):
        if not isinstance(node, dict) or part not in node:
            return None
        node = node[part]
    return node


def _cards(data: dict) -> list[tuple[str, str]]:
    """The headline numbers of a design or an MPC run."""
    out = []
    if "design" in data:
        d, v = data["design"], data.get("validation") or {}
        out.append(("designed power", _fmt(d.get("designed_power"))))
        if d.get("power_ratio") is not None:
            ref = "PRBS" if d.get("family") == "segments" else "white"
            out.append((f"guaranteed ratio ({ref}, same condition)", _fmt(d.get("power_ratio"))))
        if d.get("empirical_power_ratio") is not None:
            out.append(("empirical ratio (Monte Carlo)", _fmt(d.get("empirical_power_ratio"))))
        if v.get("fraction_app_ok") is not None:
            se = (v.get("stderr") or {}).get("fraction_app_ok")
            out.append((f"V_app(θ̂) ≤ 1/γ ({v.get('runs')} runs)",
                        f"{v['fraction_app_ok']:.3f}" + (f" ± {se:.3f}" if se is not None else "")))
        if v.get("fraction_in_si_ellipsoid") is not None:
            out.append(("θ̂ ∈ E_SI", _fmt(v["fraction_in_si_ellipsoid"])))
        alpha = _get(data, "spec.alpha")
        if alpha is not None:
            out.append(("α", _fmt(alpha)))
    else:
        for key, label in (("status", "status"), ("goal_reached", "goal reached"),
                           ("closed_loop_cost", "closed-loop cost"), ("engine", "engine")):
            if key in data:
                out.append((label, _fmt(data[key])))
        sm = data.get("step_ms") or {}
        if sm.get("median") is not None:      # (None when no sample was done)
            out.append(("step time, median", f"{sm['median']:.3f} ms"))
    return out


def _image(path: Path) -> str:
    mime = {"png": "image/png", "gif": "image/gif", "svg": "image/svg+xml"}[path.suffix.lower()[1:]]
    b64 = base64.b64encode(path.read_bytes()).decode("ascii")
    return f'<figure><img src="data:{mime};base64,{b64}" alt="{html.escape(path.stem)}">' \
           f"<figcaption>{html.escape(path.name)}</figcaption></figure>"


def render_report(data: dict, figures=(), *, title: str | None = None) -> str:
    """The report page (an HTML string) of a run.

    Parameters
    ----------
    data : dict
        The run's result.json content (JSON-ready: lists, numbers, strings).
    figures : sequence of path
        PNG, GIF or SVG files to embed, in order.
    title : str, optional
        Default: the scenario's name.

    Returns
    -------
    str

    Examples
    --------
    >>> page = render_report({"status": "completed", "closed_loop_cost": 1.5}, title="demo")
    >>> page.startswith("<!DOCTYPE html>") and "closed-loop cost" in page
    True
    """
    scen = data.get("scenario") or {}
    name = title or (scen.get("name") if isinstance(scen, dict) else None) or "idmpc run"
    desc = scen.get("description", "") if isinstance(scen, dict) else ""
    cards = "".join(f'<div class="card"><div class="k">{html.escape(k)}</div><div class="v">{v}</div></div>'
                    for k, v in _cards(data))
    figs = "".join(_image(Path(p)) for p in figures)
    notes = data.get("notes") or []
    items = "".join(f"<li>{html.escape(str(n))}</li>" for n in notes)
    note_html = f'<h2>Notes</h2><ul class="notes">{items}</ul>' if notes else ""
    sections = []
    for key, val in data.items():
        if key in ("notes", "provenance") or not isinstance(val, dict):
            continue
        sections.append(f"<h3>{html.escape(key)}</h3>{_table(val)}")
    scalars = {k: v for k, v in data.items() if not isinstance(v, dict) and k != "notes"}
    if scalars:
        sections.insert(0, f"<h3>run</h3>{_table(scalars)}")
    prov = data.get("provenance")
    prov_html = f"<h2>Provenance</h2>{_table(prov)}" if isinstance(prov, dict) else ""
    return f"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>{html.escape(name)} — idmpc report</title>
<style>{_CSS}</style>
<script>{_SCRIPT}</script>
</head>
<body>
<main>
<h1>{html.escape(name)}</h1>
<p class="lead">{html.escape(desc)}</p>
<div class="cards">{cards}</div>
{note_html}
<h2>Figures</h2>
<div class="figs">{figs or "<p>No figures were written (--no-figures).</p>"}</div>
<h2>Results</h2>
{"".join(sections)}
{prov_html}
</main>
</body>
</html>
"""


def write_report(path, data: dict, figures=(), *, title: str | None = None) -> Path:
    """Write :func:`render_report` to ``path`` atomically.

    Parameters
    ----------
    path : path
        Where (``report.html``).
    data : dict
        The run's result.json content (numpy values are converted).
    figures : sequence of path
        The figures to embed (missing files are skipped).
    title : str, optional

    Returns
    -------
    Path
    """
    plain = json.loads(json.dumps(to_jsonable(data), allow_nan=True))
    figs = [Path(f) for f in figures if f is not None and Path(f).suffix.lower() in (".png", ".gif", ".svg")
            and Path(f).is_file()]
    return atomic_write_text(path, render_report(plain, figs, title=title))
