"""The report's geometry and fit quality of one resection (a plan or one of its resections).

Its method, reference points and sphere radius or drawn curve, contour length and surface; the
fit error, recomputed by filling and fitting the plan's contour again (none for an edited
surface); and the check that the fitted surface keeps the margin its sphere was designed for.
:mod:`liverplan.outputs.report` puts them into each resection's section.
"""

from __future__ import annotations

import logging

from ..errors import LiverPlanError
from .report_tables import _e, _number, _point_cell

log = logging.getLogger(__name__)


#: The fitted surface may keep this much less than its sphere's designed margin before the
#: report warns (the exact margins are measured on a mesh of the surface).
MARGIN_LOSS_TOLERANCE_MM = 0.05


def _fit_error(plan, surface) -> dict | None:
    """Mean and largest distance of the fitted surface from the filled grid, in mm.

    The grid is filled again from the plan's contour (the plan does not keep it) and
    fitted again; the numbers are given only when that fit is the plan's surface (an
    edited surface has no fit error). Distances are at the grid points' parameters, the
    residuals that the least-squares fit minimises.
    """
    import numpy as np

    from ..planning.pipeline import _fit_surface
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
