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
"""

from __future__ import annotations

import base64
import datetime
import html
import json
import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..errors import LiverPlanError
from .render import VIEWS, margin_colours, opengl_available, opengl_backend, render_views

__all__ = [
    "REMNANT_THRESHOLDS_PERCENT",
    "write_report",
    "report_html",
    "remnant_bar_svg",
    "opengl_available",
    "opengl_backend",
    "render_views",
]

log = logging.getLogger(__name__)

#: Clinical reading of the remnant (METHOD.md 5): at least 20-30 % of the total liver for a
#: healthy liver, 30-40 % or more after chemotherapy, steatosis or cirrhosis.
REMNANT_THRESHOLDS_PERCENT = (20.0, 30.0, 40.0)

_ZONES = (  # (from %, to %, fill, bar colour, reading)
    (0.0, 20.0, "#f6d0cc", "#b3261e", "below 20 %: too small a remnant"),
    (20.0, 30.0, "#fbe3c4", "#c76a00", "20-30 %: enough only for a healthy liver"),
    (
        30.0,
        40.0,
        "#fdf3c2",
        "#8a7400",
        "30-40 %: healthy liver; borderline after chemotherapy, steatosis, cirrhosis",
    ),
    (40.0, 100.0, "#d9eed7", "#22782f", "40 % or more: enough for an impaired liver too"),
)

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

#: The fitted surface may keep this much less than its sphere's designed margin before the
#: report warns (the exact margins are measured on a mesh of the surface).
MARGIN_LOSS_TOLERANCE_MM = 0.05

#: Samples of the report's resectograms: a 240-pixel panel needs no more.
RESECTOGRAM_RESOLUTION = (96, 96)


def _e(value: Any) -> str:
    return html.escape(str(value), quote=True)


def _hex(rgb: Sequence[float]) -> str:
    return "#" + "".join(f"{round(255 * c):02x}" for c in rgb)


def _number(
    value: Any, digits: int, *, key: str | None = None, unit: str = "", css: str = "num", scale: float = 1.0
) -> str:
    """A table cell showing ``value * scale`` rounded; ``data-value`` keeps ``value`` exactly."""
    if value is None:
        return f'<td class="{css}">n/a</td>'
    key_attribute = f' data-key="{_e(key)}"' if key else ""
    shown = f"{float(value) * scale:.{digits}f}{unit}"
    return f'<td class="{css}"{key_attribute} data-value="{_e(repr(value))}">{_e(shown)}</td>'


def remnant_bar_svg(remnant_percent: float, *, width: int = 720) -> str:
    """The remnant percentage as a horizontal bar against the clinical thresholds.

    Parameters
    ----------
    remnant_percent : float
        Remnant volume over total liver volume, in percent (clamped to [0, 100] for drawing).
    width : int
        Width of the drawing in pixels.

    Returns
    -------
    str : an inline ``<svg>`` element (no external resources).
    """
    value = float(remnant_percent)
    left, right, top, height = 10.0, width - 10.0, 26.0, 30.0

    def x(percent: float) -> float:
        return left + (right - left) * min(max(percent, 0.0), 100.0) / 100.0

    zone = next(z for z in _ZONES if z[0] <= min(max(value, 0.0), 100.0) <= z[1])
    parts = [
        f'<svg width="{width}" height="92" viewBox="0 0 {width} 92" '
        f'role="img" aria-label="remnant {value:.1f} % of the total liver volume">',
        f"<title>Remnant {value:.1f} % of the total liver volume; thresholds 20, 30, 40 %</title>",
    ]
    for low, high, fill, _, reading in _ZONES:
        parts.append(
            f'<rect x="{x(low):.1f}" y="{top}" width="{x(high) - x(low):.1f}" height="{height}" fill="{fill}">'
            f"<title>{_e(reading)}</title></rect>"
        )
    bar = height * 0.44
    parts.append(
        f'<rect class="remnant-bar" x="{left}" y="{top + (height - bar) / 2:.1f}" width="{x(value) - left:.1f}" '
        f'height="{bar:.1f}" fill="{zone[3]}"/>'
    )
    for threshold in REMNANT_THRESHOLDS_PERCENT:
        parts.append(
            f'<line x1="{x(threshold):.1f}" y1="{top - 4}" x2="{x(threshold):.1f}" y2="{top + height + 4}" '
            f'stroke="#333" stroke-width="1.5" stroke-dasharray="4 2"/>'
            f'<text x="{x(threshold):.1f}" y="{top + height + 18}" font-size="12" text-anchor="middle" '
            f'fill="#333">{threshold:.0f} %</text>'
        )
    parts.append(
        f'<line x1="{x(value):.1f}" y1="{top - 6}" x2="{x(value):.1f}" y2="{top + height + 2}" stroke="#000" stroke-width="2"/>'
        f'<text x="{min(max(x(value), left + 60), right - 60):.1f}" y="{top - 10}" font-size="14" font-weight="600" '
        f'text-anchor="middle">remnant {value:.1f} %</text>'
        f'<text x="{left}" y="{top + height + 18}" font-size="12" fill="#555">0 %</text>'
        f'<text x="{right}" y="{top + height + 18}" font-size="12" fill="#555" text-anchor="end">100 %</text>'
        "</svg>"
    )
    return "".join(parts)


def _volumes_section(volumes: dict | None) -> str:
    if volumes is None:
        return '<div class="note">The plan has not been evaluated: re-evaluate it on its case to get volumes.</div>'
    rows = [
        ("Resected volume", "resected_ml", 1, " ml"),
        ("Remnant volume", "remnant_ml", 1, " ml"),
        ("Total liver volume", "total_ml", 1, " ml"),
        ("Remnant / total", "remnant_percent", 1, " %"),
        ("Tumour volume", "tumour_ml", 2, " ml"),
    ]
    body = "".join(
        f"<tr><th>{label}</th>{_number(volumes.get(key), digits, key=f'volumes.{key}', unit=unit)}</tr>"
        for label, key, digits, unit in rows
        if key in volumes
    )
    spacing = volumes.get("spacing_mm")
    if spacing is not None:
        spacing_text = " x ".join(f"{float(s):g}" for s in spacing)
        body += f'<tr><th>Voxel size</th><td class="num">{_e(spacing_text)} mm</td></tr>'
    if volumes.get("barrier_voxels") is not None:
        body += f"<tr><th>Barrier voxels (assigned to a side)</th>{_number(volumes['barrier_voxels'], 0, key='volumes.barrier_voxels')}</tr>"
    reading = ""
    if volumes.get("remnant_percent") is not None:
        percent = float(volumes["remnant_percent"])
        zone = next(z for z in _ZONES if z[0] <= min(max(percent, 0.0), 100.0) <= z[1])
        reading = f"<p>{remnant_bar_svg(percent)}</p><p>Reading: {_e(zone[4])}.</p>"
    return reading + f"<table>{body}</table>"


def _tumour_number(margin: dict, index: int) -> int:
    """1-based tumour number shown to the surgeon (margins are listed per tumour, in order)."""
    stored = margin.get("tumour_index")
    return stored + 1 if isinstance(stored, int) and not isinstance(stored, bool) else index + 1


def _cut_cell(margin: dict) -> str:
    depth = margin.get("penetration_mm")
    inside = f" (surface up to {float(depth):.1f} mm inside it)" if depth else ""
    return f'<td class="bad">CUTS THROUGH THE TUMOUR: no margin{_e(inside)}</td>'


def _margins_section(margins: list[dict], threshold_mm: float) -> str:
    if not margins:
        return "<p>No safety margin (no tumour, or the plan has not been evaluated).</p>"
    head = (
        "<tr><th>Tumour</th><th>Safety margin</th><th>Surface through the tumour</th>"
        f"<th>Surface area closer than {threshold_mm:g} mm</th></tr>"
    )
    rows = []
    for index, margin in enumerate(margins):
        cuts = bool(margin.get("cuts_tumour"))
        minimum = margin.get("min_mm")
        below = minimum is not None and float(minimum) < threshold_mm
        fraction = margin.get("fraction_below_threshold")
        cells = [
            f"<td>{_e(_tumour_number(margin, index))}</td>",
            _number(
                minimum,
                2,
                key=f"margins.{index}.min_mm",
                unit=" mm",
                css="num bad" if (cuts or below) else "num",
            ),
            _cut_cell(margin) if cuts else "<td>no</td>",
            _number(fraction, 1, key=f"margins.{index}.fraction_below_threshold", unit=" %", scale=100.0),
        ]
        rows.append(f'<tr class="{"cut" if cuts else ""}">{"".join(cells)}</tr>')
    return f"<table>{head}{''.join(rows)}</table>"


def _contacts_section(contacts: list[dict], vessel_names: Sequence[str]) -> str:
    """Per vessel: number of crossings and the largest calibre; then every crossing."""
    if not contacts and not vessel_names:
        return "<p>The case has no vessels: no contacts to report.</p>"
    names = list(dict.fromkeys([*vessel_names, *(c.get("vessel", "?") for c in contacts)]))
    rows = []
    for name in names:
        mine = [c for c in contacts if c.get("vessel") == name]
        calibres = [float(c["calibre_mm"]) for c in mine if c.get("calibre_mm") is not None]
        largest = (
            _number(max(calibres), 1, key=f"vessel_contacts.largest_calibre_mm.{name}", unit=" mm")
            if calibres
            else "<td>-</td>"
        )
        rows.append(
            f"<tr><th>{_e(name)}</th>{_number(len(mine), 0, key=f'vessel_contacts.count.{name}')}{largest}</tr>"
        )
    table = (
        "<table><tr><th>Vessel</th><th>Crossings</th><th>Largest calibre divided</th></tr>"
        + "".join(rows)
        + "</table>"
    )
    if not contacts:
        return table + "<p>The resection surface crosses no vessel.</p>"
    detail = []
    for index, contact in enumerate(contacts):
        centre = contact.get("centre_mm")
        centre_text = ", ".join(f"{float(v):.1f}" for v in centre) if isinstance(centre, list) else ""
        detail.append(
            f"<tr><td>{_e(contact.get('vessel', '?'))}</td>"
            + _number(contact.get("calibre_mm"), 1, key=f"vessel_contacts.{index}.calibre_mm", unit=" mm")
            + _number(
                contact.get("equivalent_diameter_mm"),
                1,
                key=f"vessel_contacts.{index}.equivalent_diameter_mm",
                unit=" mm",
            )
            + _number(contact.get("area_mm2"), 1, key=f"vessel_contacts.{index}.area_mm2", unit=" mm²")
            + _number(contact.get("length_mm"), 1, key=f"vessel_contacts.{index}.length_mm", unit=" mm")
            + f"<td>({_e(centre_text)})</td></tr>"
        )
    return (
        table
        + "<table><tr><th>Vessel</th><th>Calibre</th><th>Equivalent diameter</th><th>Cross-section</th>"
        + "<th>Length of the cut</th><th>Centre (LPS, mm)</th></tr>"
        + "".join(detail)
        + "</table>"
    )


def _key_value_table(items: dict, *, digits: int | None = None, unit: str = "") -> str:
    rows = []
    for key, value in items.items():
        if digits is not None and isinstance(value, (int, float)) and not isinstance(value, bool):
            rows.append(f"<tr><th>{_e(key)}</th>{_number(value, digits, unit=unit)}</tr>")
        else:
            shown = ", ".join(str(v) for v in value) if isinstance(value, (list, tuple)) else value
            rows.append(f"<tr><th>{_e(key)}</th><td>{_e(shown)}</td></tr>")
    return f"<table>{''.join(rows)}</table>"


def _timings_section(timings: dict) -> str:
    if not timings:
        return "<p>No timings (the plan was not computed in this run).</p>"
    rows = "".join(
        f"<tr><th>{_e(stage)}</th>{_number(seconds, 1, key=f'timings_s.{stage}', unit=' ms', scale=1000.0)}</tr>"
        for stage, seconds in timings.items()
    )
    total = sum(float(s) for s in timings.values())
    return f"<table>{rows}<tr><th>total</th>{_number(total, 1, unit=' ms', scale=1000.0)}</tr></table>"


def _point_text(point) -> str:
    return "(" + ", ".join(f"{float(x):.1f}" for x in point) + ")"


def _point_cell(point, key: str) -> str:
    exact = json.dumps([float(x) for x in point])
    return f'<td data-key="{_e(key)}" data-value="{_e(exact)}">{_e(_point_text(point))}</td>'


def _fit_error(plan, surface) -> dict | None:
    """Mean and largest distance of the fitted surface from the filled grid, in mm.

    The grid is filled again from the plan's contour (the plan does not keep it) and
    fitted again; the numbers are given only when that fit is the plan's surface (an
    edited surface has no fit error). Distances are at the grid points' parameters, the
    residuals that the least-squares fit minimises.
    """
    import numpy as np

    from ..planning.plan import _fit_surface
    from ..stages.filling import Sphere, fill_contour

    if getattr(surface, "fit_max_mm", None) is None or plan.contour_points is None:
        return None
    parameters = plan.parameters
    sphere = None
    if parameters.method == "sphere" and parameters.conform_to_sphere and plan.p_internal is not None:
        radius = float(np.linalg.norm(np.asarray(plan.p_internal) - plan.p_external))
        sphere = Sphere(tuple(float(x) for x in plan.p_external), radius)
    filling_log = logging.getLogger("liverplan.stages.filling")
    level = filling_log.level
    filling_log.setLevel(logging.ERROR)  # planning already told the user about this grid
    try:
        grid = fill_contour(plan.contour_points, shape=parameters.grid, conform=sphere)
        again = _fit_surface(grid, parameters)
    except LiverPlanError as exc:
        log.info("fit error not recomputed: %s", exc)
        return None
    finally:
        filling_log.setLevel(level)
    control = np.asarray(surface.control_points)
    scale = max(float(np.ptp(control.reshape(-1, 3), axis=0).max()), 1.0)
    same = any(
        candidate.shape == control.shape and np.allclose(candidate, control, rtol=0, atol=1e-6 * scale)
        for candidate in (again.control_points, again.control_points[::-1])
    )
    if not same:
        return None
    residuals = np.linalg.norm(again.evaluate(grid.u, grid.v, grid=True) - grid.points, axis=-1)
    return {"mean_mm": float(residuals.mean()), "max_mm": float(residuals.max()), "rms_mm": float(surface.fit_rms_mm)}


def _designed_margin(resection, case) -> tuple[float, float, float] | None:
    """(designed margin, radius, farthest point of its tumours from P_E) of a sphere
    resection (a plan or one of its resections), mm."""
    import numpy as np

    from ..kernels.geometry import points_of

    if resection.parameters.method != "sphere" or resection.p_internal is None or case is None or not case.tumours:
        return None
    targets = _targets(resection, case)
    radius = float(np.linalg.norm(np.asarray(resection.p_internal) - resection.p_external))
    farthest = max(float(np.linalg.norm(points_of(case.tumours[t]) - resection.p_external, axis=1).max()) for t in targets)
    return radius - farthest, radius, farthest


def _targets(resection, case) -> list[int]:
    """0-based tumours a resection is meant to remove (every tumour when it does not say)."""
    tumours = getattr(resection, "tumours", getattr(resection, "resection_tumours", None))
    count = len(case.tumours) if case is not None else 0
    return [t for t in (range(count) if tumours is None else tumours) if t < count]


def _method_text(resection) -> str:
    method = getattr(resection, "method", None) or resection.parameters.method
    return {
        "sphere": "sphere through the reference points P<sub>I</sub>, P<sub>E</sub>",
        "curve": "closed curve drawn on the liver",
        "auto": "automatic proposal (the smallest sphere keeping the margin)",
    }.get(method, _e(method))


def _geometry_rows(plan, surface, fit: dict | None) -> str:
    """Method, reference points and radius (or the curve), contour, surface and fit error
    of ``plan``: a plan, or one of its resections (same fields)."""
    rows = []
    if plan is None:
        pass
    elif plan.parameters.method == "sphere" and plan.p_internal is not None:
        import numpy as np

        radius = float(np.linalg.norm(np.asarray(plan.p_internal) - plan.p_external))
        rows += [
            f"<tr><th>Method</th><td>{_method_text(plan)}</td></tr>",
            f"<tr><th>Internal point P<sub>I</sub> (LPS, mm)</th>{_point_cell(plan.p_internal, 'geometry.p_internal')}</tr>",
            f"<tr><th>External point P<sub>E</sub> (LPS, mm)</th>{_point_cell(plan.p_external, 'geometry.p_external')}</tr>",
            f"<tr><th>Sphere radius |P<sub>I</sub> - P<sub>E</sub>|</th>{_number(radius, 1, key='geometry.radius_mm', unit=' mm')}</tr>",
        ]
    elif plan.curve_points is not None:
        rows.append(f"<tr><th>Method</th><td>{_method_text(plan)}</td></tr>")
        rows.append(f"<tr><th>Drawn curve</th><td>{len(plan.curve_points)} control points</td></tr>")
    perimeter = (plan.efa or {}).get("perimeter_mm") if plan is not None else None
    if perimeter is not None:
        rows.append(f"<tr><th>Contour length</th>{_number(perimeter, 1, key='geometry.perimeter_mm', unit=' mm')}</tr>")
    if surface is None:
        return f"<table>{''.join(rows)}</table>"
    degree = " x ".join(map(str, surface.degree))
    rows.append(f"<tr><th>Surface</th><td>{_e(type(surface).__name__)}, degree {_e(degree)}, "
                f"{_e(' x '.join(map(str, surface.control_points.shape[:2])))} control points</td></tr>")
    if fit is not None:
        rows += [
            f"<tr><th>Fit error: mean distance from the filled grid</th>{_number(fit['mean_mm'], 2, key='fit.mean_mm', unit=' mm')}</tr>",
            f"<tr><th>Fit error: largest distance</th>{_number(fit['max_mm'], 2, key='fit.max_mm', unit=' mm')}</tr>",
        ]
    elif getattr(surface, "fit_max_mm", None) is None:
        rows.append("<tr><th>Fit error</th><td>none: the surface was edited after the fit</td></tr>")
    else:
        rows.append(f"<tr><th>Fit error: largest distance</th>{_number(surface.fit_max_mm, 2, key='fit.max_mm', unit=' mm')}</tr>")
    return f"<table>{''.join(rows)}</table>"


def _margin_loss_warning(resection, case, margins) -> str:
    """The report's check that the fitted surface keeps the margin its sphere was designed
    for (the plan's own warning of :func:`liverplan.planning.plan.designed_margin_warnings`,
    with a coarser tolerance, is left out of the report's warning list)."""
    designed = _designed_margin(resection, case)
    kept = [float(margins[t].min_mm) for t in _targets(resection, case) if t < len(margins)]
    if designed is None or not kept:
        return ""
    margin, radius, farthest = designed
    if min(kept) >= margin - MARGIN_LOSS_TOLERANCE_MM:
        return ""
    return (
        f'<div class="warn" id="margin-loss">The fitted surface keeps {min(kept):.2f} mm where its sphere was designed for '
        f"{margin:.2f} mm (radius {radius:.1f} mm minus the farthest tumour point, {farthest:.1f} mm from P<sub>E</sub>): "
        f"the fit loses {margin - min(kept):.2f} mm. Enlarge the radius (move P<sub>I</sub> deeper), or use more "
        "control points (B-spline surface).</div>"
    )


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


def _numbers_of_resection(entry: dict, number: int, threshold_mm: float) -> str:
    """A resection's volumes, its tumours and its surface's margin to each of them."""
    key = f"resections.{number}"
    removed = ", ".join(str(t) for t in entry.get("tumours_removed", [])) or "none"
    cuts = entry.get("cuts_tumours") or []
    rows = [
        f"<tr><th>Resected volume (this resection)</th>{_number(entry.get('resected_ml'), 1, key=f'{key}.resected_ml', unit=' ml')}</tr>",
        f"<tr><th>Removed by this resection only</th>{_number(entry.get('exclusive_ml'), 1, key=f'{key}.exclusive_ml', unit=' ml')}</tr>",
        f"<tr><th>Tumours it removes</th><td>{_e(removed)}</td></tr>",
    ]
    if cuts:
        rows.append(f'<tr class="cut"><th>Tumours its surface cuts</th><td class="bad">{_e(", ".join(map(str, cuts)))}</td></tr>')
    for index, value in enumerate(entry.get("margins_mm") or []):
        css = "num bad" if float(value) < threshold_mm else "num"
        rows.append(
            f"<tr><th>Margin of its surface to tumour {index + 1}</th>"
            f"{_number(value, 2, key=f'{key}.margins_mm.{index}', unit=' mm', css=css)}</tr>"
        )
    return f"<table>{''.join(rows)}</table>"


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


def _trade_off_table(proposal: dict | None, number: int) -> str:
    """A proposal's trade-off table: the best sphere's predicted resected volume at each
    margin (1, 5, 10 mm and the target), and what the plan achieved."""
    if not proposal or not proposal.get("trade_off"):
        return ""
    key = f"resections.{number}.proposal"
    target = float(proposal.get("target_margin_mm", float("nan")))
    rows = []
    for index, row in enumerate(proposal["trade_off"]):
        mark = " (target)" if float(row["margin_mm"]) == target else ""
        rows.append(
            f"<tr><td>{float(row['margin_mm']):g} mm{mark}</td>"
            + _number(row.get("predicted_resected_ml"), 1, key=f"{key}.trade_off.{index}.predicted_resected_ml", unit=" ml")
            + _number(row.get("radius_mm"), 1, key=f"{key}.trade_off.{index}.radius_mm", unit=" mm")
            + "</tr>"
        )
    if target not in [float(r["margin_mm"]) for r in proposal["trade_off"]]:
        rows.append(f"<tr><td>{target:g} mm (target)</td><td>-</td><td>-</td></tr>")
    achieved = (
        f"<p>Proposed: exact margin {_e(_format(proposal.get('margin_mm'), 2))} mm (target {target:g} mm), "
        f"resected {_e(_format(proposal.get('resected_ml'), 1))} ml measured on its own.</p>"
    )
    return (
        f'<h3>Trade-off of the automatic proposal</h3><table class="trade-off" data-key="{_e(key)}">'
        "<tr><th>Margin</th><th>Predicted resected volume</th><th>Sphere radius</th></tr>"
        + "".join(rows) + "</table>" + achieved
    )


def _format(value, digits: int) -> str:
    return "-" if value is None else f"{float(value):.{digits}f}"


def _combined_section(plan, summary: dict) -> str:
    """Plans with several resections: the combined numbers and the overlap, the findings."""
    if not plan.several or summary.get("volumes") is None:
        return ""
    volumes = summary["volumes"]
    rows = "".join(
        f"<tr><td>{_e(e.get('name'))}</td>"
        + _number(e.get("resected_ml"), 1, key=f"resections.{n}.resected_ml", unit=" ml")
        + _number(e.get("exclusive_ml"), 1, key=f"resections.{n}.exclusive_ml", unit=" ml")
        + f"<td>{_e(', '.join(map(str, e.get('tumours_removed', []))) or 'none')}</td></tr>"
        for n, e in enumerate(summary["resections"])
    )
    table = (
        '<table id="resections"><tr><th>Resection</th><th>Resected</th><th>Removed by it only</th><th>Tumours</th></tr>'
        + rows
        + f"<tr><th>Combined (overlap counted once)</th>{_number(volumes.get('resected_ml'), 1, key='volumes.resected_ml', unit=' ml')}"
        + "<td></td><td></td></tr>"
        + f'<tr><th>Overlap (removed by two or more)</th>{_number(volumes.get("overlap_ml", 0.0), 1, key="volumes.overlap_ml", unit=" ml")}'
        + "<td></td><td></td></tr></table>"
    )
    findings = "".join(f'<div class="alert finding">{_e(f)}: the plan is invalid.</div>' for f in summary.get("findings", []))
    return f"<h2>Resections ({len(summary['resections'])}, evaluated together)</h2>{findings}{table}"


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
