"""A commissioning's report: one self-contained HTML file - Plotly inlined from
the installed `plotly` package, every figure's data embedded, nothing loaded from the
network - with the identified tables beside the thesis's (Tables 2-1..2-3 of the payload
nearest the estimate, with % differences), the design, the verification (predicted vs
measured) and each step's rig time. A failed or cancelled commissioning shows what it
reached and why it stopped.

`render_report(commissioning)` takes the commissioning as the API shows it (a dict).
"""

from __future__ import annotations

import html
import json
import math
from pathlib import Path
from typing import Any

import plotly

from hardware.params import FRICTION, PAYLOADS, PayloadModel

PLOTLY_JS = Path(plotly.__file__).parent / "package_data" / "plotly.min.js"
PLOT_CONFIG = {"displaylogo": False, "responsive": True, "showLink": False}
STYLE = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1100px; color: #222; }
h1 { font-size: 1.5em; } h2 { font-size: 1.2em; margin-top: 1.8em; border-bottom: 1px solid #ccc; }
table { border-collapse: collapse; margin: 0.6em 0; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.6em; text-align: right; }
th:first-child, td:first-child { text-align: left; }
.summary td { text-align: left; }
.status-completed { color: #1a7f37; } .status-failed, .status-cancelled { color: #b42318; }
.bad { color: #b42318; } .good { color: #1a7f37; } .note { color: #555; font-size: 0.9em; }
.figure { width: 100%; height: 420px; } .figure.tall { height: 560px; }
"""


def render_report(c: dict[str, Any]) -> str:
    """The report of commissioning `c` (`GET /api/commissioning/{id}`'s body)."""
    results = c.get("results") or {}
    thesis = nearest_thesis(results)
    sections = [
        _summary(c, results, thesis),
        _identified(results, thesis),
        _design(results),
        _verification(results),
        _steps(results),
    ]
    figures = [section_figure for _, section_figure in sections if section_figure]
    body = "\n".join(text for text, _ in sections)
    scripts = "\n".join(
        f"Plotly.newPlot({json.dumps(div)}, {_js(data)}, {_js(layout)}, {_js(PLOT_CONFIG)});"
        for figure in figures
        for div, data, layout in figure
    )
    title = f"Commissioning {c.get('id')}: {c.get('payload_label', '')}"
    return f"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<title>{_e(title)}</title>
<style>{STYLE}</style>
<script>{PLOTLY_JS.read_text(encoding="utf-8")}</script>
</head>
<body>
<h1>{_e(title)}</h1>
{body}
<script>
{scripts}
</script>
</body>
</html>
"""


# -- the thesis's payload ---------------------------------------------------------------


def nearest_thesis(results: dict[str, Any]) -> PayloadModel:
    """The thesis payload nearest `payload_estimate_g`, else the one whose G_R b1 is
    nearest the identified b1, else 0 g."""
    estimate = results.get("payload_estimate_g")
    if isinstance(estimate, int | float) and math.isfinite(estimate):
        return PAYLOADS[min(PAYLOADS, key=lambda g: abs(g - estimate))]
    b1 = _rigid(results).get("b1")
    if isinstance(b1, int | float):
        return min(PAYLOADS.values(), key=lambda m: abs(m.rigid.b1 - b1))
    return PAYLOADS[0]


def _rigid(results: dict[str, Any]) -> dict[str, Any]:
    rigid = results.get("rigid") or {}
    if "b1" in rigid:
        return rigid
    return ((results.get("model") or {}).get("G_R")) or {}


def _modes(results: dict[str, Any], key: str) -> list[dict[str, Any]]:
    strain = results.get("strain") or {}
    modes = strain.get(key)
    if modes is None:
        modes = (results.get("model") or {}).get(key)
    return sorted(modes or [], key=lambda m: m.get("frequency_hz") or 0.0)


# -- sections: (html, figures) ----------------------------------------------------------

Figure = tuple[str, list[dict[str, Any]], dict[str, Any]]


def _summary(
    c: dict[str, Any], results: dict[str, Any], thesis: PayloadModel
) -> tuple[str, list[Figure]]:
    status = str(c.get("status"))
    rows = [
        ("Status", f'<span class="status-{_e(status)}">{_e(status)}</span>'),
        ("Step", _e(c.get("step"))),
        ("Reason", _e(c.get("reason") or "-")),
        ("Payload label", _e(c.get("payload_label"))),
        ("Verification step", f"{_n(c.get('verify_step_deg'))} deg"),
        ("Rig time", f"{_n(c.get('rig_time_s'))} s"),
        ("Payload estimate", f"{_n(results.get('payload_estimate_g'))} g"),
        ("Compared with", f"the thesis's {thesis.payload_g} g payload (Tables 2-1..2-3)"),
        ("Model", _e(results.get("model_id") or "none stored")),
        ("Started", _e(c.get("created_at"))),
        ("Ended", _e(c.get("ended_at") or "-")),
    ]
    table = "".join(f"<tr><th>{k}</th><td>{v}</td></tr>" for k, v in rows)
    return f'<h2>Summary</h2><table class="summary">{table}</table>', []


def _identified(results: dict[str, Any], thesis: PayloadModel) -> tuple[str, list[Figure]]:
    parts = ["<h2>Identified model beside the thesis's</h2>"]
    rigid = _rigid(results)
    if rigid:
        r = thesis.rigid
        rows = [(name, rigid.get(name), getattr(r, name)) for name in ("b1", "a2", "a3")]
        parts.append("<h3>G_R = b1 / (s (s&sup2; + a2 s + a3)) (Table 2-1)</h3>" + _compare(rows))
    else:
        parts.append('<p class="note">No rigid-body (Algorithm I) result.</p>')
    figures: list[Figure] = []
    scatter: list[dict[str, Any]] = []
    for key, title, theirs in (
        ("base_modes", "Base strain modes, G_2 (Table 2-2)", thesis.base_modes),
        ("second_modes", "Second strain modes, G_3 (Table 2-3)", thesis.second_modes),
    ):
        ours = _modes(results, key)
        if not ours:
            parts.append(f'<p class="note">{title}: not identified.</p>')
            continue
        rows = []
        for i, mode in enumerate(ours):
            ref = theirs[i] if i < len(theirs) else None
            for name, label in (
                ("frequency_hz", "f [Hz]"),
                ("damping", "&zeta;"),
                ("gain", "gain [V/A]"),
            ):
                rows.append((f"mode {i + 1} {label}", mode.get(name), getattr(ref, name, None)))
        parts.append(f"<h3>{title}</h3>" + _compare(rows))
        short = key.split("_")[0]
        scatter.append(
            _trace(
                [m.get("frequency_hz") for m in ours],
                [m.get("damping") for m in ours],
                f"identified {short}",
                "markers",
                hover=MODE_HOVER,
            )
        )
        scatter.append(
            _trace(
                [m.frequency_hz for m in theirs],
                [m.damping for m in theirs],
                f"thesis {short} ({thesis.payload_g} g)",
                "markers",
                symbol="x",
                hover=MODE_HOVER,
            )
        )
    if scatter:
        figures.append(
            (
                "figure-modes",
                scatter,
                _layout("Strain modes: identified vs thesis", "frequency [Hz]", "damping"),
            )
        )
        parts.append('<div id="figure-modes" class="figure"></div>')
    friction = results.get("friction") or {}
    values = [(name, friction.get(name)) for name in ("breakaway_a", "kinetic_a")]
    for d in friction.get("directions") or []:
        sign = "+" if d.get("direction", 0) > 0 else "-"
        values += [(f"{name} ({sign})", d.get(name)) for name in ("breakaway_a", "kinetic_a")]
    values = [(name, value) for name, value in values if _real(value)]
    if values:
        rows = [(name, value, _thesis_friction(name)) for name, value in values]
        parts.append("<h3>Friction (beside Eq 2-19)</h3>" + _compare(rows))
    else:
        parts.append('<p class="note">No friction result.</p>')
    return "\n".join(parts), figures


MODE_HOVER = "%{x:.3f} Hz<br>damping ζ %{y:.4f}"


def _thesis_friction(name: str) -> float | None:
    if "breakaway" in name:
        return FRICTION.breakaway_a
    if "kinetic" in name:
        return FRICTION.kinetic_a
    return None


TIME_HOVER = "t %%{x:.3f} s<br>%%{y:.3f} %s"
EFFORT_ROWS = (
    ("effort", "effort", "y", TIME_HOVER % "A"),
    ("base_strain", "base strain", "y2", TIME_HOVER % "V"),
    ("second_strain", "second strain", "y2", TIME_HOVER % "V"),
)
"""The effort on its own axis [A] above both strains on theirs [V]."""
METRIC_NAMES = {"overshoot": "overshoot [%]"}
"""Metrics shown in another unit than stored: the overshoot, a fraction, in percent (as the
Commission page shows it)."""


def _metric(name: str, value: Any) -> str:
    return _n(100.0 * value if name == "overshoot" and _real(value) else value)


def _design(results: dict[str, Any]) -> tuple[str, list[Figure]]:
    controller = results.get("controller")
    if not controller:
        return '<h2>Design</h2><p class="note">No controller designed.</p>', []
    gains = controller.get("gains") or {}
    rows = "".join(f"<tr><td>{_e(k)}</td><td>{_n(v)}</td></tr>" for k, v in gains.items())
    preflight = controller.get("preflight") or {}
    verdict = str(preflight.get("verdict"))
    analysis = preflight.get("analysis") or {}
    margins = "".join(
        f"<tr><td>{_e(k)}</td><td>{_n(v)}</td></tr>" for k, v in _scalars(analysis).items()
    )
    return (
        f"<h2>Design</h2><p>Controller <b>{_e(controller.get('type'))}</b>; pre-flight"
        f' verdict <b class="{"good" if verdict == "stable" else "bad"}">{_e(verdict)}</b>:'
        f" {_e(preflight.get('detail'))}</p>"
        f"<h3>Gains</h3><table><tr><th>gain</th><th>value</th></tr>{rows}</table>"
        f"<h3>Pre-flight analysis and margins</h3>"
        f"<table><tr><th>quantity</th><th>value</th></tr>{margins}</table>",
        [],
    )


def _verification(results: dict[str, Any]) -> tuple[str, list[Figure]]:
    predicted, measured = results.get("predicted") or {}, results.get("measured") or {}
    if not predicted and not measured:
        return '<h2>Verification</h2><p class="note">No verification run.</p>', []
    parts = ["<h2>Verification: predicted vs measured</h2>"]
    figures: list[Figure] = []
    p, m = predicted.get("signals") or {}, measured.get("signals") or {}
    angle = [
        _trace(s.get("t", []), _degrees(s.get("angle", [])), name, "lines", hover=TIME_HOVER % "°")
        for s, name in ((p, "predicted"), (m, "measured"))
        if s
    ]
    if angle:
        figures.append(("figure-angle", angle, _layout("Angle", "t [s]", "angle [deg]")))
        parts.append('<div id="figure-angle" class="figure"></div>')
    effort = [
        {
            **_trace(s.get("t", []), s.get(channel, []), f"{name} {label}", "lines", hover=hover),
            "yaxis": axis,
        }
        for s, name in ((p, "predicted"), (m, "measured"))
        if s
        for channel, label, axis, hover in EFFORT_ROWS
        if s.get(channel)
    ]
    if effort:
        layout = _layout("Effort and strains", "t [s]", "effort [A]")
        layout["xaxis"]["anchor"] = "y2"
        layout["yaxis"]["domain"] = [0.55, 1.0]
        layout["yaxis2"] = {"title": {"text": "strain [V]"}, "domain": [0.0, 0.45]}
        figures.append(("figure-effort", effort, layout))
        parts.append('<div id="figure-effort" class="figure tall"></div>')
    names = [k for k in {**_scalars(predicted), **_scalars(measured)} if k not in ("signals",)]
    rows = "".join(
        f"<tr><td>{_e(METRIC_NAMES.get(k, k))}</td><td>{_metric(k, predicted.get(k))}</td>"
        f"<td>{_metric(k, measured.get(k))}</td></tr>"
        for k in names
    )
    parts.append(
        "<h3>Metrics</h3><table><tr><th>metric</th><th>predicted</th><th>measured</th></tr>"
        f"{rows}</table>"
    )
    agreement = results.get("agreement") or {}
    if agreement:
        within = agreement.get("within_target")
        rows = "".join(f"<tr><td>{_e(k)}</td><td>{_n(v)}</td></tr>" for k, v in agreement.items())
        parts.append(
            f'<h3>Agreement <span class="{"good" if within else "bad"}">'
            f"({'within' if within else 'outside'} the 2 deg RMS target)</span></h3>"
            f"<table><tr><th>quantity</th><th>value</th></tr>{rows}</table>"
        )
    if results.get("time_optimal_s") is not None:
        parts.append(
            f"<p>Time-optimal move on the identified G_R: {_n(results['time_optimal_s'])} s.</p>"
        )
    return "\n".join(parts), figures


def _steps(results: dict[str, Any]) -> tuple[str, list[Figure]]:
    steps = results.get("steps") or {}
    if not steps:
        return '<h2>Steps</h2><p class="note">No step reported.</p>', []
    rows = "".join(
        f"<tr><td>{_e(name)}</td><td>{_e(s.get('status'))}</td><td>{_n(s.get('rig_time_s'))}</td>"
        f"<td>{_e(s.get('identification_id', '-'))}</td><td>{_e(s.get('run_id', '-'))}</td></tr>"
        for name, s in steps.items()
        if isinstance(s, dict)
    )
    total = sum(s.get("rig_time_s") or 0.0 for s in steps.values() if isinstance(s, dict))
    return (
        "<h2>Steps and rig time</h2><table><tr><th>step</th><th>status</th><th>rig time [s]</th>"
        f"<th>identification</th><th>run</th></tr>{rows}"
        f"<tr><th>total</th><td></td><th>{_n(total)}</th><td></td><td></td></tr></table>",
        [],
    )


# -- helpers ----------------------------------------------------------------------------


def _compare(rows: list[tuple[str, Any, Any]]) -> str:
    """A table: quantity, identified, thesis, difference [%]."""
    body = "".join(
        f"<tr><td>{name}</td><td>{_n(ours)}</td><td>{_n(theirs)}</td>"
        f"<td>{_percent(ours, theirs)}</td></tr>"
        for name, ours, theirs in rows
    )
    return (
        "<table><tr><th>quantity</th><th>identified</th><th>thesis</th><th>difference</th></tr>"
        f"{body}</table>"
    )


def _percent(ours: Any, theirs: Any) -> str:
    if not (_real(ours) and _real(theirs)) or theirs == 0:
        return "-"
    return f"{100.0 * (ours - theirs) / abs(theirs):+.1f} %"


def _real(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


def _scalars(d: dict[str, Any]) -> dict[str, Any]:
    """The entries of `d` that are numbers, booleans or short strings (not lists, dicts)."""
    return {k: v for k, v in d.items() if v is None or isinstance(v, bool | int | float | str)}


def _n(x: Any) -> str:
    if isinstance(x, bool):
        return "yes" if x else "no"
    if _real(x):
        return f"{x:.4g}"
    return "-" if x is None else _e(x)


def _degrees(values: list[Any]) -> list[float | None]:
    return [None if v is None else math.degrees(v) for v in values]


def _trace(
    x: list[Any], y: list[Any], name: str, mode: str, symbol: str | None = None, *, hover: str
) -> dict[str, Any]:
    """A scatter trace; `hover`: its hover label's template, with units."""
    trace: dict[str, Any] = {
        "x": x,
        "y": y,
        "name": name,
        "mode": mode,
        "type": "scatter",
        "hovertemplate": hover,
    }
    if symbol:
        trace["marker"] = {"symbol": symbol, "size": 10}
    return trace


def _layout(title: str, x: str, y: str) -> dict[str, Any]:
    return {
        "title": {"text": title},
        "xaxis": {"title": {"text": x}},
        "yaxis": {"title": {"text": y}},
        "margin": {"t": 50, "r": 20},
    }


def _js(value: Any) -> str:
    """JSON inside a <script>: no `</` can close it."""
    return json.dumps(value, allow_nan=False).replace("</", "<\\/")


def _e(x: Any) -> str:
    return html.escape("" if x is None else str(x))
