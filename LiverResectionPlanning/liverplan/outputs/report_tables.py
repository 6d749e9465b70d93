"""The report's cells and tables: numbers that carry their exact value, and the tabular sections.

Every number is a cell printed rounded with its exact value in ``data-value`` and its summary
field in ``data-key`` (:func:`_number`). The sections built here from the plan's summary: the
remnant bar against the clinical thresholds (inline SVG), volumes, per-tumour safety margins,
vessel contacts, key-value tables (parameters, inputs), timings, a resection's own numbers, the
trade-off table of an automatic proposal and the combined numbers of several resections.
:mod:`liverplan.outputs.report` assembles them into the page.
"""

from __future__ import annotations

import html
import json
from collections.abc import Sequence
from typing import Any

__all__ = ["REMNANT_THRESHOLDS_PERCENT", "remnant_bar_svg"]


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
