"""The plan report: one self-contained ``report.html``.

Everything is inside the file (inline CSS, PNG renders as base64 data URIs, the remnant bar
as inline SVG, the plan summary as embedded JSON), so it can be mailed or archived alone.
Sections: alerts and warnings, the remnant percentage against the clinical thresholds
(20 %, 30 %, 40 %, METHOD.md 5), volumes, per-tumour safety margins (METHOD.md 6), vessel
contacts, for plans with several resections their combined numbers, overlap and the
findings that make the plan invalid, one section per resection (method, reference points
and radius or the drawn curve, the fit error, a warning when the fitted surface keeps less
margin than its sphere was designed for, its volume, exclusive volume, tumours and margins,
the trade-off table of its automatic proposal, the resectogram of
:mod:`liverplan.outputs.resectogram`), offscreen 3D views of the surface clipped to the liver with the closest
tumour-surface point pair (:mod:`liverplan.outputs.render`), parameters, inputs and timings.
It prints to A4 (``@page``; figures, tables and images never split across pages).

Every number is printed rounded and also carried exactly in the cell's ``data-value``
attribute (``data-key`` names the summary field), so scripts can read the report back.

This module assembles the page and its figures (the resectograms, the 3D views); the cells
and tables are in :mod:`liverplan.outputs.report_tables`, each resection's geometry and fit
quality in :mod:`liverplan.outputs.report_geometry`.
"""

from __future__ import annotations

import base64
import datetime
import json
import logging
from collections.abc import Sequence
from pathlib import Path

from ..errors import LiverPlanError
from .render import VIEWS, margin_colours, opengl_available, opengl_backend, render_views
from .report_geometry import _fit_error, _geometry_rows, _margin_loss_warning
from .report_tables import (
    _combined_section,
    _contacts_section,
    _e,
    _hex,
    _key_value_table,
    _margins_section,
    _numbers_of_resection,
    _point_text,
    _timings_section,
    _trade_off_table,
    _volumes_section,
)

__all__ = [
    "write_report",
    "report_html",
    "opengl_available",
    "opengl_backend",
    "render_views",
]

log = logging.getLogger(__name__)


_CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Helvetica,Arial,sans-serif;margin:2em auto;max-width:1100px;
color:#1d1d1f;line-height:1.4;padding:0 1em}
h1{font-size:1.6em;margin-bottom:.1em}h2{font-size:1.2em;margin-top:1.6em;border-bottom:1px solid #ddd}
.sub{color:#666;margin-top:0}
table{border-collapse:collapse;margin:.5em 0}th,td{border:1px solid #d0d0d0;padding:.3em .7em;text-align:left}
th{background:#f3f3f5}td.num{text-align:right;font-variant-numeric:tabular-nums}
.alert{border-left:6px solid #b3261e;background:#fbe9e7;padding:.6em 1em;margin:.6em 0}
.warn{border-left:6px solid #c76a00;background:#fff4e5;padding:.6em 1em;margin:.6em 0}
.note{border-left:6px solid #777;background:#f3f3f5;padding:.6em 1em;margin:.6em 0}
tr.cut td{background:#fbe9e7}.bad{color:#b3261e;font-weight:600}
figure{display:inline-block;margin:.5em 1em .5em 0}figure img{border:1px solid #ddd;max-width:100%}
figcaption{color:#555;font-size:.9em}
.swatch{display:inline-block;width:1.1em;height:1.1em;vertical-align:middle;margin:0 .3em 0 1em;border:1px solid #999}
code{font-size:.9em}
figure.resectogram img{max-width:100%;height:auto}
@page{size:A4;margin:14mm 12mm}
@media print{body{max-width:none;margin:0;padding:0;font-size:10pt}
h1,h2,h3{break-after:avoid;page-break-after:avoid}
figure,table,tr,img,svg,.alert,.warn,.note,.views{break-inside:avoid;page-break-inside:avoid}
figure{display:block;margin:.4em 0}img{max-width:100%;height:auto}
figure.view{display:inline-block;width:48%;margin:.4em 1% .4em 0;vertical-align:top}
section.resection+section.resection{break-before:page;page-break-before:always}
.swatch{-webkit-print-color-adjust:exact;print-color-adjust:exact}
body{-webkit-print-color-adjust:exact;print-color-adjust:exact}}
"""


#: Samples of the report's resectograms: a 240-pixel panel needs no more.
RESECTOGRAM_RESOLUTION = (96, 96)


def _resectogram_figure(plan, case, rg) -> str:
    data = base64.b64encode(rg.png()).decode("ascii")
    crossings = len(rg.crossings)
    on_skirt = sum(c.on_skirt for c in rg.crossings)
    skirt = f" ({on_skirt} on the extension beyond the patch, drawn on its edge)" if on_skirt else ""
    caption = (
        f"Resectogram of {rg.name}: the surface unrolled into its (u, v) square, coloured by the signed distance "
        "to the nearest tumour and to each vessel (colour steps of the margin map; pale outside the liver, "
        f"its edge black). Smallest margin {rg.min_margin_mm:.2f} mm (cross) at surface point "
        f"{_point_text(rg.min_on_surface_mm)}; {crossings} vessel crossing(s){skirt}, circled with their calibre in mm."
    )
    return (
        f'<figure class="resectogram"><img class="resectogram" data-resection="{_e(rg.name)}" alt="{_e(caption)}" '
        f'src="data:image/png;base64,{data}"><figcaption>{_e(caption)}</figcaption></figure>'
    )


def _resection_sections(plan, case, *, uncertainty_mm: float, summary: dict) -> str:
    """One section per resection: method and geometry, fit error, margin-loss warning,
    (several resections) its volumes, tumours and margins, its proposal's trade-off table,
    its resectogram."""
    from .resectogram import resectogram

    listed = list(plan.resections)
    entries = summary.get("resections") or [{}] * len(listed)
    threshold = float(plan.parameters.margin_threshold_mm)
    maps: dict[str, object] = {}
    problem = ""
    if case is not None and case.tumours:
        try:
            # Exact distances where the colours change; farther ones only need their sign.
            band = threshold + uncertainty_mm
            computed = resectogram(
                plan, case, resolution=RESECTOGRAM_RESOLUTION, uncertainty_mm=uncertainty_mm, exact_within_mm=band
            )
            maps = {number: rg for number, rg in enumerate(computed)}
        except LiverPlanError as exc:
            problem = f'<div class="note">No resectogram: {_e(exc)}</div>'
    elif case is None:
        problem = '<div class="note">No resectogram: the report was made without the case.</div>'
    several = len(listed) > 1 or plan.several
    parts = []
    for number, (resection, entry) in enumerate(zip(listed, entries)):
        name = resection.name or f"resection {number + 1}"
        fit = _fit_error(resection, resection.surface)
        figure = _resectogram_figure(plan, case, maps[number]) if number in maps else problem
        parts.append(
            f'<section class="resection" data-resection="{_e(name)}"><h2>{_e(name[:1].upper() + name[1:])}</h2>'
            + _margin_loss_warning(resection, case, plan.margins)
            + _geometry_rows(resection, resection.surface, fit)
            + (_numbers_of_resection(entry, number, threshold) if several and entry else "")
            + _trade_off_table(entry.get("proposal"), number)
            + figure
            + "</section>"
        )
    return "".join(parts)


def _views_section(plan, case, *, render: bool, views, size, uncertainty_mm: float) -> str:
    threshold = float(plan.parameters.margin_threshold_mm)
    if not render:
        return '<div class="note" id="no-images">No 3D views: rendering was turned off for this report.</div>'
    if case is None:
        return '<div class="note" id="no-images">No 3D views: the report was made without the case.</div>'
    if not opengl_available():
        return (
            '<div class="note" id="no-images">No 3D views: no OpenGL library for offscreen rendering works '
            "on this machine (install libegl1 and libgl1-mesa-dri, or libosmesa6, and make the report "
            "again). The tables above are complete.</div>"
        )
    try:
        images = render_views(plan, case, views=views, size=size, uncertainty_mm=uncertainty_mm)
    except LiverPlanError as exc:
        log.warning("rendering failed: %s", exc)
        return f'<div class="note" id="no-images">No 3D views: {_e(exc)}</div>'
    colours = margin_colours(threshold, uncertainty_mm)
    legend = (
        "<p>Resection surface coloured by distance to the nearest tumour:"
        f'<span class="swatch" style="background:{_hex(colours["inside"])}"></span>inside a tumour'
        f'<span class="swatch" style="background:{_hex(colours["below"])}"></span>below {threshold:g} mm'
        f'<span class="swatch" style="background:{_hex(colours["band"])}"></span>'
        f"{threshold:g} to {threshold + uncertainty_mm:g} mm"
        f'<span class="swatch" style="background:{_hex(colours["above"])}"></span>'
        f"{threshold + uncertainty_mm:g} mm or more; only its part inside the liver is drawn. Liver translucent, "
        "its resected part in blue-green; tumours purple; portal vein light blue, hepatic veins dark blue; the "
        "contour black; white balls joined by a black segment: the closest tumour-surface point pair.</p>"
    )
    figures = []
    for name, png in images.items():
        data = base64.b64encode(png).decode("ascii")
        caption = {
            "anterior": "Anterior view (patient's right on the left)",
            "superior": "Superior view (anterior up, patient's left on the left)",
            "resection": "Facing the resection surface from the remnant side",
        }.get(name, f"{name.capitalize()} view")
        figures.append(
            f'<figure class="view"><img class="view" data-view="{_e(name)}" alt="{_e(caption)}" width="{size[0]}" '
            f'height="{size[1]}" src="data:image/png;base64,{data}"><figcaption>{_e(caption)}</figcaption></figure>'
        )
    return f'<div class="views">{legend}{"".join(figures)}</div>'


def report_html(
    plan,
    case=None,
    *,
    title: str | None = None,
    views: Sequence[str] = ("anterior", "resection"),
    size: tuple[int, int] = (800, 600),
    render: bool = True,
    uncertainty_mm: float = 5.0,
) -> str:
    """The text of a plan's report (see :func:`write_report`)."""
    from .. import __version__

    unknown = [v for v in ([views] if isinstance(views, str) else views) if v not in VIEWS]
    if unknown:
        from ..errors import InputError

        raise InputError(f"unknown view(s) {unknown}: choose among {', '.join(VIEWS)}")
    summary = plan.summary()
    parameters = plan.parameters
    threshold = float(parameters.margin_threshold_mm)
    heading = title or f"Resection plan: {plan.case_name}"
    made = datetime.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z")
    alerts = [
        f'<div class="alert">The resection surface cuts through tumour {i + 1}: it has no safety margin. '
        "Move the surface away from the tumour (reference points or control points).</div>"
        for i, m in enumerate(summary["margins"])
        if m.get("cuts_tumour")
    ]
    listed = summary["warnings"]
    if case is not None:
        # The report checks the margin each sphere was designed for itself, per resection
        # and more finely: the plan's warning of the same loss would say it twice.
        from ..planning.plan import MARGIN_LOSS_PHRASE

        listed = [w for w in listed if MARGIN_LOSS_PHRASE not in w]
    warnings = "".join(f"<li>{_e(w)}</li>" for w in listed)
    inputs = {
        name: f"{record.get('path', '')} (SHA-256 {record.get('sha256', '')})"
        for name, record in plan.inputs.items()
    }
    # "</" would end the script element early; JSON allows the escaped slash.
    embedded = json.dumps(summary, allow_nan=False).replace("</", "<\\/")
    sections = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>{_e(heading)}</title><style>{_CSS}</style></head><body>",
        f"<h1>{_e(heading)}</h1>",
        f'<p class="sub">Case <b>{_e(plan.case_name)}</b> &middot; method {_e(parameters.method)} &middot; '
        f"{_e(parameters.surface)} surface, degree {_e(' x '.join(map(str, parameters.degree)))} &middot; "
        f"liverplan {_e(plan.version)} (report by {_e(__version__)}) &middot; {_e(made)}</p>",
        *alerts,
        f'<div class="warn"><b>Warnings</b><ul>{warnings}</ul></div>' if warnings else "",
        "<h2>Volumes</h2>",
        _volumes_section(summary["volumes"]),
        _combined_section(plan, summary),
        f"<h2>Safety margins (threshold {threshold:g} mm)</h2>",
        _margins_section(summary["margins"], threshold),
        "<h2>Vessel contacts</h2>",
        _contacts_section(summary["vessel_contacts"], list(case.vessels) if case is not None else []),
        _resection_sections(plan, case, uncertainty_mm=uncertainty_mm, summary=summary),
        "<h2>3D views</h2>",
        _views_section(plan, case, render=render, views=views, size=size, uncertainty_mm=uncertainty_mm),
        "<h2>Plan parameters</h2>",
        _key_value_table(parameters.to_dict()),
        "<h2>Inputs</h2>",
        _key_value_table(inputs) if inputs else "<p>Built in memory (no input files).</p>",
        "<h2>Timings</h2>",
        _timings_section(summary["timings_s"]),
        f'<script type="application/json" id="plan-summary">{embedded}</script>',
        "</body></html>",
    ]
    return "\n".join(s for s in sections if s) + "\n"


def write_report(
    plan,
    case,
    path,
    *,
    title: str | None = None,
    views: Sequence[str] = ("anterior", "resection"),
    size: tuple[int, int] = (800, 600),
    render: bool = True,
    uncertainty_mm: float = 5.0,
) -> Path:
    """Write a self-contained HTML report of a plan, atomically.

    Parameters
    ----------
    plan : ResectionPlan
    case : Case or None
        The case the plan was made on, for the 3D views (None: no views).
    path : str or Path
        The ``.html`` file to write (parent folders are made).
    title : str, optional
        Heading (default "Resection plan: <case name>").
    views : sequence of str
        Camera directions of the renders (:data:`liverplan.outputs.render.VIEWS`).
    size : (width, height)
        Pixels of each render.
    render : bool
        False: no renders (the report says so); the tables are always there. When no
        OpenGL library works (:func:`opengl_available`) the report says that instead.
    uncertainty_mm : float
        Yellow band of the margin map above ``plan.parameters.margin_threshold_mm``.

    Returns
    -------
    Path of the written report.
    """
    from ..cases.io import write_text

    text = report_html(
        plan, case, title=title, views=views, size=size, render=render, uncertainty_mm=uncertainty_mm
    )
    return write_text(path, text)
