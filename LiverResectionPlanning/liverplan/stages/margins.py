"""Safety margins and vessel contacts of a resection surface (METHOD.md section 6).

For every point of the resection surface inside the liver, the exact distance to the
closest point of each tumour's triangle surface (point-to-triangle, not vertex-to-vertex);
the margin of a tumour is the smallest. A surface that enters a tumour has no margin: it
is flagged (``cuts_tumour``) and its ``min_mm`` is minus the deepest penetration, never a
positive number. Sign convention everywhere: distances are negative inside a tumour.

Only the vertices that can matter are measured exactly (docs/algorithms.md, "Safety
margins"): the distance ``d`` of a point to a mesh lies in ``[d_v - h, d_v]``, with ``d_v``
the distance to the nearest mesh vertex (a KD-tree) and ``h`` the largest distance from a
point of a triangle to its nearest corner; exact evaluation (VTK's cell locator, exact
point-to-triangle, signed by the angle-weighted pseudonormal) is needed only where these
bounds cannot decide.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from vtkmodules.util import numpy_support
from vtkmodules.vtkCommonDataModel import vtkPolyData
from vtkmodules.vtkFiltersCore import vtkPolyDataConnectivityFilter
from vtkmodules.vtkRenderingCore import vtkColorTransferFunction

from ..errors import InputError
from ..kernels.distance import (
    ClosedSurface,
    clip_by_values,
    clip_inside,
    closed_surface,
    exact_signed,
    lower_bounds,
    mesh_list,
    signed_distances,
    signed_near,
    triangle_areas,
    triangle_mesh,
    unique_edges,
    vertex_bands,
)
from ..kernels.geometry import (
    pairs_within,
    points_of,
    polydata_from_arrays,
    segments_cross_triangles,
    triangles_of,
)

__all__ = [
    "Margin",
    "VesselContact",
    "safety_margins",
    "in_liver_part",
    "margin_map",
    "vessel_contacts",
    "contact_counts",
    "risk_colours",
    "margin_colours",
    "clip_inside",
    "signed_distances",
    "DISTANCE_ARRAY",
    "RISK_ARRAY",
]


#: Name of the per-point signed distance array added by :func:`margin_map`.
DISTANCE_ARRAY = "DistanceToTumour_mm"


#: The plan's margin map is exact up to the threshold plus this (mm): the default
#: uncertainty band and 5 mm more; farther points only need to show "beyond the band".
MAP_EXACT_BEYOND_THRESHOLD_MM = 10.0

#: Name of the per-point risk class array added by :func:`margin_map`.
RISK_ARRAY = "MarginRisk"


@dataclass(frozen=True)
class Margin:
    """Safety margin of one tumour.

    Attributes
    ----------
    tumour_index : int
        Position of the tumour in the ``tumours`` argument (0-based).
    min_mm : float
        Smallest distance from the in-liver resection surface's vertices to the tumour
        surface (exact point-to-triangle), in mm. When ``cuts_tumour``: minus the deepest
        penetration of the surface into the tumour (0.0 when only triangle interiors
        cross it), never positive.
    closest_on_surface, closest_on_tumour : (3,) float ndarray
        Where ``min_mm`` is attained (the deepest surface point when cut), LPS mm.
    cuts_tumour : bool
        The surface enters the tumour: a vertex inside it, or a triangle crossing it.
    fraction_below_threshold : float
        Area fraction of the in-liver surface closer than ``threshold_mm`` to the tumour
        (each vertex carries a third of its triangles' area).
    threshold_mm : float
    penetration_mm : float
        Deepest vertex inside the tumour (0.0 when not cut).
    surface_area_mm2 : float
        Area of the in-liver resection surface that was measured.
    """

    tumour_index: int
    min_mm: float
    closest_on_surface: np.ndarray
    closest_on_tumour: np.ndarray
    cuts_tumour: bool
    fraction_below_threshold: float
    threshold_mm: float
    penetration_mm: float = 0.0
    surface_area_mm2: float = 0.0


@dataclass(frozen=True)
class VesselContact:
    """One place where the resection surface crosses a vessel.

    Attributes
    ----------
    vessel : str
        Name of the vessel (the key of the ``vessels`` dict).
    index : int
        Number of the contact within that vessel, largest cross-section first.
    centre_mm : (3,) float ndarray
        Area centroid of the cross-section (the surface's part inside the vessel), LPS mm.
    area_mm2 : float
        Area of that cross-section.
    calibre_mm : float
        Approximate vessel calibre: minor diameter of the ellipse with the same second
        moments as the cross-section (``4 sqrt(lambda_min)``), which an oblique cut
        through a round vessel does not inflate.
    equivalent_diameter_mm : float
        Diameter of the circle of the same area, ``2 sqrt(A / pi)``.
    length_mm : float
        Major diameter of that ellipse (the cut's extent along the vessel).
    """

    vessel: str
    index: int
    centre_mm: np.ndarray
    area_mm2: float
    calibre_mm: float
    equivalent_diameter_mm: float
    length_mm: float


def _surface_crosses(points, triangles, lower, longest, solid: ClosedSurface) -> bool:
    """Whether a surface triangle crosses the tumour surface (both ways: a surface edge
    through a tumour triangle, or a tumour edge through a surface triangle).

    ``lower`` bounds each surface vertex's distance to the tumour from below; ``longest``
    is the surface's longest edge. An edge touching the tumour has both ends within its
    length of it, and a triangle meeting the tumour's box has its corners within its
    diameter of the box, so only a few primitives near the tumour are tested.
    """
    close = lower[triangles] <= longest
    edges = unique_edges(triangles[np.sum(close, axis=1) >= 2])
    length = np.linalg.norm(points[edges[:, 1]] - points[edges[:, 0]], axis=1)
    near = np.maximum(lower[edges[:, 0]], lower[edges[:, 1]]) <= length
    edges, length = edges[near], length[near]
    t_points, t_triangles = solid.points, solid.triangles
    if len(edges):
        middle = 0.5 * (points[edges[:, 0]] + points[edges[:, 1]])
        e, t = pairs_within(middle, 0.5 * length + solid.triangle_radius, solid.triangle_centroids)
        tri = t_triangles[t]
        start, end = points[edges[e, 0]], points[edges[e, 1]]
        if segments_cross_triangles(start, end, *(t_points[tri[:, k]] for k in range(3))).any():
            return True
    # Tumour edges through surface triangles that come near the tumour's box.
    candidates = triangles[np.any(close, axis=1)]
    corners = points[candidates]
    overlapping = np.all((corners.max(axis=1) >= solid.low) & (corners.min(axis=1) <= solid.high), axis=1)
    if not overlapping.any():
        return False
    s_triangles = candidates[overlapping]
    s_centroids = points[s_triangles].mean(axis=1)
    s_radius = np.linalg.norm(points[s_triangles] - s_centroids[:, None], axis=2).max(axis=1)
    t_edges = solid.edges
    middle = 0.5 * (t_points[t_edges[:, 0]] + t_points[t_edges[:, 1]])
    s, e = pairs_within(s_centroids, s_radius + 0.5 * solid.longest_edge, middle)
    tri = s_triangles[s]
    start, end = t_points[t_edges[e, 0]], t_points[t_edges[e, 1]]
    return bool(segments_cross_triangles(start, end, *(points[tri[:, k]] for k in range(3))).any())


def in_liver_part(surface, liver) -> vtkPolyData:
    """The part of the resection surface inside the liver (what margins and contacts measure).

    Pass it with ``liver=None`` to :func:`safety_margins` and :func:`vessel_contacts` to
    clip once for both.
    """
    return _in_liver_surface(surface, liver)[0]


def _in_liver_surface(surface, liver) -> tuple[vtkPolyData, np.ndarray, np.ndarray]:
    surface, points, triangles = triangle_mesh(surface, "the resection surface")
    if liver is None:
        return surface, points, triangles
    clipped = clip_inside(surface, liver)
    points, triangles = points_of(clipped), triangles_of(clipped)
    if len(triangles) == 0:
        raise InputError("the resection surface has no part inside the liver: no margin can be measured")
    return clipped, points, triangles


def safety_margins(surface, tumours, *, liver=None, threshold_mm: float = 10.0) -> list[Margin]:
    """Safety margin of each tumour (METHOD.md section 6).

    Parameters
    ----------
    surface : vtkPolyData
        Resection surface (triangles, LPS mm), e.g. ``BezierSurface.mesh()``.
    tumours : vtkPolyData or sequence of vtkPolyData
        Closed tumour surfaces.
    liver : vtkPolyData, optional
        Closed liver surface: only the part of the resection surface inside it counts.
    threshold_mm : float
        Margin the plan must keep; ``fraction_below_threshold`` is the area fraction of
        the in-liver surface closer than this.

    Returns
    -------
    list of Margin, one per tumour, in the given order.
    """
    threshold_mm = float(threshold_mm)
    if not np.isfinite(threshold_mm) or threshold_mm < 0:
        raise InputError(f"threshold_mm must be a non-negative number, got {threshold_mm}")
    tumour_list = mesh_list(tumours, "tumours")
    if not tumour_list:
        raise InputError("no tumour given: a safety margin needs at least one closed tumour surface")
    _, points, triangles = _in_liver_surface(surface, liver)
    areas, longest = triangle_areas(points, triangles)
    return [
        _margin(
            number,
            points,
            triangles,
            areas,
            longest,
            closed_surface(mesh, f"tumour {number + 1}"),
            threshold_mm,
        )
        for number, mesh in enumerate(tumour_list)
    ]


def _margin(number, points, triangles, areas, longest, solid: ClosedSurface, threshold_mm: float) -> Margin:
    total_area = float(areas.sum())
    # The distance to the tumour's box bounds the distance from below: points farther than
    # both the threshold and an upper bound of the minimum cannot matter, so the rest of
    # the work is on the few points near the tumour.
    box_distance = solid.box_distance(points)
    # The grid's bound is at least the box distance; the nearest vertex distances of the
    # points nearest by either bound an upper bound of the minimum.
    grid_lower = solid.grid.lower(points)
    probes = np.unique([int(np.argmin(box_distance)), int(np.argmin(grid_lower))])
    cutoff = max(threshold_mm, float(solid.bounds(points[probes])[1].min()))
    near = np.flatnonzero(box_distance <= cutoff)
    near_points = points[near]
    # Nothing farther than the cutoff can be the minimum or below the threshold: the bound
    # grid rules most points out at once, and the KD-tree search of the others stops just
    # above it (a full-range query of every point was most of this stage's time).
    beyond = cutoff * (1 + 1e-9) + 1e-9
    lower, upper = grid_lower[near], np.full(len(near), np.inf)
    close = np.flatnonzero(lower <= beyond)
    bound, upper[close] = solid.bounds(near_points[close], beyond=beyond)
    lower[close] = np.maximum(lower[close], bound)
    # Those the bounds leave in doubt (a candidate for the minimum, or on both sides of the
    # threshold) take the tighter bound of their nearest vertices' own triangles.
    doubt = close[(lower[close] <= upper.min()) | ((lower[close] < threshold_mm) & (upper[close] >= threshold_mm))]
    lower[doubt] = np.maximum(lower[doubt], solid.local_lower(near_points[doubt], beyond=beyond))
    lower = np.maximum(lower, box_distance[near])
    boxed = np.flatnonzero(box_distance[near] == 0)
    signed = np.full(len(near), np.nan)
    signed[boxed] = exact_signed(solid.distance, near_points[boxed])
    inside = boxed[signed[boxed] < 0]
    if len(inside):
        cut, best = True, int(inside[np.argmin(signed[inside])])
    else:
        # Candidates for the minimum: lower bound not above the best upper bound.
        best_upper = min(upper.min(), signed[boxed].min() if len(boxed) else np.inf)
        candidates = np.flatnonzero(np.isnan(signed) & (lower <= best_upper))
        signed[candidates] = exact_signed(solid.distance, near_points[candidates])
        best = int(np.nanargmin(signed))
        lower_all = box_distance.copy()
        lower_all[near] = lower
        cut = _surface_crosses(points, triangles, lower_all, longest, solid)
    # Below the threshold: decided by the bounds where they can, exactly elsewhere.
    undecided = np.flatnonzero(np.isnan(signed) & (lower < threshold_mm) & (upper >= threshold_mm))
    signed[undecided] = exact_signed(solid.distance, near_points[undecided])
    below = np.zeros(len(points), bool)
    below[near] = np.where(np.isnan(signed), upper < threshold_mm, signed < threshold_mm)
    penetration = float(max(0.0, -signed[best])) if cut else 0.0
    # Each vertex carries a third of the area of its triangles.
    below_area = float(areas @ below[triangles].sum(axis=1)) / 3.0
    return Margin(
        tumour_index=number,
        min_mm=(-penetration if penetration > 0 else 0.0) if cut else float(signed[best]),
        closest_on_surface=near_points[best].copy(),
        closest_on_tumour=solid.closest_point(near_points[best]),
        cuts_tumour=bool(cut),
        fraction_below_threshold=below_area / total_area if total_area > 0 else 0.0,
        threshold_mm=threshold_mm,
        penetration_mm=penetration,
        surface_area_mm2=total_area,
    )


def margin_map(
    surface,
    tumours,
    *,
    threshold_mm: float = 10.0,
    uncertainty_mm: float = 5.0,
    exact_within_mm: float | None = None,
    exact_below_mm: float | None = None,
) -> vtkPolyData:
    """The resection surface with per-point distances to the tumours, for risk display.

    Parameters
    ----------
    surface : vtkPolyData
        Resection surface (triangles, LPS mm). Not modified.
    tumours : vtkPolyData or sequence of vtkPolyData
        Closed tumour surfaces.
    threshold_mm, uncertainty_mm : float
        The margin and the width of the uncertainty band above it, for ``MarginRisk``.
    exact_within_mm : float, optional
        Distances are exact up to this (default: everywhere; the plan's evaluation uses
        threshold + :data:`MAP_EXACT_BEYOND_THRESHOLD_MM`). Farther points, found by the tumours' vertex bounds (``d_v - h <=
        d``, :meth:`ClosedSurface.bounds`), take no exact distance: they get the
        distance to the nearest tumour vertex ``d_v``, at least ``exact_within_mm`` and
        at most their distance plus ``h``, so their risk class (0) is right.
    exact_below_mm : float, optional
        With it (the plan's evaluation passes the threshold), distances are exact below
        it and wherever the bounds cannot prove the risk class; elsewhere (up to
        ``exact_within_mm``, which is then at least threshold + uncertainty) a vertex
        gets the middle of its vertex bounds (:meth:`ClosedSurface.bounds`): within
        ``h / 2`` of its distance (1.1 mm on liver-case-a's tumour) and in its exact
        risk class. Vertices without a tumour vertex within ``exact_within_mm + h`` get
        a lower bound of at least ``exact_within_mm``. A third of the exact evaluations
        on liver-case-a (docs/performance.md): the map is what is shown, the margins
        are measured by :func:`safety_margins`.

    Returns
    -------
    vtkPolyData
        A copy of the surface with point arrays ``DistanceToTumour_mm`` (float64, exact
        signed distance to the nearest tumour up to ``exact_within_mm``, negative inside
        one; the active scalars)
        and ``MarginRisk`` (uint8: 0 beyond the band, 1 in the uncertainty band
        ``[threshold, threshold + uncertainty)``, 2 below the margin, 3 inside a tumour),
        for the usual colouring: red below the margin, yellow in the band (see
        :func:`risk_colours`).
    """
    surface, points, _ = triangle_mesh(surface, "the resection surface")
    tumour_list = mesh_list(tumours, "tumours")
    reach = np.inf if exact_within_mm is None else float(exact_within_mm)
    solids = [closed_surface(mesh, f"tumour {number + 1}") for number, mesh in enumerate(tumour_list)]
    if exact_below_mm is not None:
        steps = np.array([0.0, threshold_mm, threshold_mm + uncertainty_mm])
        reach = max(reach, float(steps[-1]))
        distance = _bounded_map(points, solids, reach=reach, below=float(exact_below_mm), steps=steps)
    else:
        distance = np.full(len(points), np.inf)
        for solid in solids:
            # Points whose lower bound is beyond the reach keep the vertex distance (an upper
            # bound within h); the others, the part near the tumour, take an exact distance.
            lower, upper = solid.bounds(points)
            near = np.flatnonzero(lower < reach)
            distance = np.minimum(distance, upper)
            distance[near] = np.minimum(distance[near], exact_signed(solid.distance, points[near]))
    risk = np.zeros(len(points), np.uint8)
    risk[distance < threshold_mm + uncertainty_mm] = 1
    risk[distance < threshold_mm] = 2
    risk[distance < 0] = 3
    output = vtkPolyData()
    output.ShallowCopy(surface)
    values = numpy_support.numpy_to_vtk(distance, deep=True)
    values.SetName(DISTANCE_ARRAY)
    classes = numpy_support.numpy_to_vtk(risk, deep=True)
    classes.SetName(RISK_ARRAY)
    output.GetPointData().AddArray(classes)
    output.GetPointData().AddArray(values)
    output.GetPointData().SetActiveScalars(DISTANCE_ARRAY)
    return output


def _bounded_map(points: np.ndarray, solids, *, reach: float, below: float, steps: np.ndarray) -> np.ndarray:
    """Distances to the nearest tumour for :func:`margin_map` with ``exact_below_mm``.

    Per tumour, bounds ``lower <= d <= upper`` (the vertex bounds where the distance may
    be within ``reach``; exact in the tumour's box where the bound grid does not prove
    the point outside, as the sign is in doubt there); the
    nearest tumour's distance lies in ``[min lower, min upper]``. A vertex whose
    interval starts at ``below`` or more and lies in one risk class (``steps``: 0,
    threshold, threshold + uncertainty) keeps the interval's middle; the others are
    evaluated exactly, for each tumour that can be the nearest.
    """
    count = len(points)
    # The values that are not exact are the middles of the bounds, so they depend on the
    # bounds: always from the bound grids, also in a plan's first evaluation (which would
    # otherwise take the box's, ClosedSurface.grid), so that every evaluation of a surface
    # gives the same map.
    for solid in solids:
        solid.bound_grid()
    lowers, uppers = np.empty((len(solids), count)), np.full((len(solids), count), np.inf)
    known = np.zeros((len(solids), count), bool)
    for k, solid in enumerate(solids):
        lower, uppers[k] = lower_bounds(solid, points, reach, upper=True)
        lower = np.maximum(lower, solid.box_distance(points))
        boxed = np.flatnonzero(solid.in_box(points))
        boxed = boxed[solid.grid.lower_and_sign(points[boxed])[1] <= 0]
        lower[boxed] = uppers[k, boxed] = exact_signed(solid.distance, points[boxed])
        known[k, boxed] = True
        lowers[k] = lower
    low, high = lowers.min(axis=0), uppers.min(axis=0)
    undecided = _undecided(low, high, below, steps)
    # The points left in doubt take the tighter bounds of their nearest vertices' own
    # triangles before any exact evaluation.
    for k, solid in enumerate(solids):
        doubt = undecided[~known[k, undecided] & (lowers[k, undecided] <= high[undecided])]
        lowers[k, doubt] = np.maximum(lowers[k, doubt], solid.local_lower(points[doubt], beyond=reach))
    low = lowers.min(axis=0)
    distance = np.where(np.isfinite(high), 0.5 * (low + high), low)
    undecided = _undecided(low, high, below, steps)
    for k, solid in enumerate(solids):
        # Only a tumour whose lower bound is within the nearest's upper bound can be the nearest.
        wanted = undecided[~known[k, undecided] & (lowers[k, undecided] <= high[undecided])]
        lowers[k, wanted] = exact_signed(solid.distance, points[wanted])
        known[k, wanted] = True
    distance[undecided] = lowers[:, undecided].min(axis=0)
    return distance


def _undecided(low, high, below: float, steps: np.ndarray) -> np.ndarray:
    """Points whose interval ``[low, high]`` starts below ``below`` or spans two classes."""
    classes = np.searchsorted(steps, low, side="right"), np.searchsorted(steps, high, side="right")
    return np.flatnonzero((low < below) | (classes[0] != classes[1]))


def risk_colours(*, threshold_mm: float = 10.0, uncertainty_mm: float = 5.0) -> vtkColorTransferFunction:
    """Colours for ``DistanceToTumour_mm``: dark red inside a tumour, red below the
    margin, yellow in the uncertainty band, green beyond (steps, not a gradient)."""
    colours = vtkColorTransferFunction()
    steps = [
        (-1e6, (0.45, 0.0, 0.0)),
        (0.0, (0.9, 0.1, 0.1)),
        (threshold_mm, (1.0, 0.85, 0.1)),
        (threshold_mm + uncertainty_mm, (0.3, 0.75, 0.3)),
    ]
    for (value, colour), (following, _) in zip(steps, steps[1:] + [(1e6, None)]):
        colours.AddRGBSegment(value, *colour, np.nextafter(following, -np.inf), *colour)
    return colours


def vessel_contacts(surface, vessels, *, liver=None, min_area_mm2: float = 0.5) -> list[VesselContact]:
    """Where the resection surface crosses each vessel.

    The surface is clipped by each vessel's exact signed distance; each connected piece
    of the part inside the vessel is one contact (a cross-section of the vessel).

    Parameters
    ----------
    surface : vtkPolyData
        Resection surface (triangles, LPS mm).
    vessels : dict of str -> vtkPolyData
        Closed vessel surfaces by name ("portal", "hepatic", ...).
    liver : vtkPolyData, optional
        Count only crossings inside the liver.
    min_area_mm2 : float
        Smaller cross-sections (slivers where the surface grazes a vessel) are ignored.

    Returns
    -------
    list of VesselContact, by vessel (the dict's order), largest cross-section first.
    Count them per vessel with :func:`contact_counts`.
    """
    if not isinstance(vessels, dict):
        raise InputError(
            f"vessels must be a dict of name -> closed vtkPolyData, got {type(vessels).__name__}"
        )
    cut, points, triangles = _in_liver_surface(surface, liver)
    bands = vertex_bands(points, triangles)  # the same mesh for every vessel
    contacts: list[VesselContact] = []
    for name, mesh in vessels.items():
        solid = closed_surface(mesh, f"the {name} vessel")
        # Exact values where the clip interpolates (within an edge of the vessel).
        values = signed_near(solid, points, np.inf, triangles, per_vertex_band=True, bands=bands)
        # Only triangles with a corner in the vessel have a part in it: clip those alone.
        touching = np.any(values[triangles] <= 0, axis=1)
        if not touching.any():
            continue
        piece = polydata_from_arrays(points, triangles[touching])
        section = clip_by_values(piece, values)
        contacts.extend(_sections(str(name), section, min_area_mm2))
    return contacts


def _sections(name: str, section: vtkPolyData, min_area_mm2: float) -> list[VesselContact]:
    if section.GetNumberOfPolys() == 0:
        return []
    connectivity = vtkPolyDataConnectivityFilter()
    connectivity.SetInputData(section)
    connectivity.SetExtractionModeToAllRegions()
    connectivity.ColorRegionsOn()
    connectivity.Update()
    output = connectivity.GetOutput()
    points, triangles = points_of(output), triangles_of(output)
    cell_regions = output.GetCellData().GetArray("RegionId")
    if cell_regions is not None:
        region = numpy_support.vtk_to_numpy(cell_regions).astype(np.int64)
    else:  # some VTK builds colour the points only; a triangle's corners share a region
        region = numpy_support.vtk_to_numpy(output.GetPointData().GetArray("RegionId")).astype(np.int64)[
            triangles[:, 0]
        ]
    a, b, c = (points[triangles[:, k]] for k in range(3))
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    count = int(region.max()) + 1
    region_area = np.bincount(region, weights=area, minlength=count)
    centroid = (a + b + c) / 3.0
    centre = np.stack(
        [np.bincount(region, weights=area * centroid[:, k], minlength=count) for k in range(3)], 1
    )
    centre /= np.maximum(region_area, 1e-300)[:, None]
    found = []
    for r in np.flatnonzero(region_area >= min_area_mm2):
        mine = region == r
        # Second moments of the triangles about the centre: int x x^T dA =
        # A / 12 (a a^T + b b^T + c c^T + s s^T), s = a + b + c (uniform triangle).
        pa, pb, pc = a[mine] - centre[r], b[mine] - centre[r], c[mine] - centre[r]
        s = pa + pb + pc
        moments = sum(np.einsum("i,ij,ik->jk", area[mine], u, u) for u in (pa, pb, pc, s)) / 12.0
        eigen = np.clip(np.linalg.eigvalsh(moments / region_area[r]), 0.0, None)
        found.append(
            (
                region_area[r],
                centre[r].copy(),
                4.0 * np.sqrt(eigen[1]),
                2.0 * np.sqrt(region_area[r] / np.pi),
                4.0 * np.sqrt(eigen[2]),
            )
        )
    found.sort(key=lambda item: -item[0])
    return [
        VesselContact(
            vessel=name,
            index=index,
            centre_mm=centre_mm,
            area_mm2=float(area_mm2),
            calibre_mm=float(calibre),
            equivalent_diameter_mm=float(equivalent),
            length_mm=float(length),
        )
        for index, (area_mm2, centre_mm, calibre, equivalent, length) in enumerate(found)
    ]


def contact_counts(contacts) -> dict[str, int]:
    """Number of contacts per vessel name."""
    counts: dict[str, int] = {}
    for contact in contacts:
        counts[contact.vessel] = counts.get(contact.vessel, 0) + 1
    return counts


def margin_colours(threshold_mm: float, uncertainty_mm: float = 5.0) -> dict[str, tuple[float, float, float]]:
    """RGB of each band of the margin map: "inside" a tumour, "below" the margin, in the
    uncertainty "band", "above" it; those of :func:`risk_colours`, the
    colours Slicer shows."""
    if not (np.isfinite(threshold_mm) and threshold_mm >= 0):
        raise InputError(f"the margin threshold must be a non-negative number of mm, got {threshold_mm}")
    if not (np.isfinite(uncertainty_mm) and uncertainty_mm >= 0):
        raise InputError(f"the uncertainty band must be a non-negative number of mm, got {uncertainty_mm}")
    function = risk_colours(threshold_mm=threshold_mm, uncertainty_mm=uncertainty_mm)
    samples = {
        "inside": -1.0,
        "below": 0.5 * threshold_mm,
        "band": threshold_mm + 0.5 * uncertainty_mm,
        "above": threshold_mm + uncertainty_mm + 1.0,
    }
    return {band: tuple(function.GetColor(value)) for band, value in samples.items()}
