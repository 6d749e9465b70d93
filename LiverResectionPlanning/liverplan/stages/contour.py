"""The resection contour on the liver surface (METHOD.md section 1).

Two ways to get it:

- :func:`spherical_contour`: the liver surface cut by the sphere centred at the external
  reference point ``P_E`` through the internal point ``P_I`` (the paper's Algorithm 1), as
  the exact intersection with the triangle mesh (mode ``"cut"``, the default) or as the
  band of mesh vertices near the sphere (mode ``"band"``, the paper's own form);
- :func:`closed_curve_on_surface`: a periodic cubic spline through points the surgeon
  places, kept on the surface.

:func:`initial_reference_points` places ``P_I`` and ``P_E`` from the liver, the tumours and
the camera. All points are (n, 3) float64 arrays in mm in the meshes' frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse
from scipy.interpolate import CubicSpline
from scipy.sparse.csgraph import connected_components, depth_first_order
from scipy.spatial import cKDTree
from vtkmodules.vtkCommonDataModel import vtkPolyData

from ..errors import InputError
from ..kernels.efa import MIN_POINTS
from ..kernels.geometry import (
    as_points,
    centre_of_mass,
    clean_triangulate,
    enclosed_volume_mm3,
    points_of,
    triangles_of,
)

__all__ = [
    "Contour",
    "MODES",
    "TIE_FRACTION",
    "MAX_GAP_EDGES",
    "initial_reference_points",
    "spherical_contour",
    "closed_curve_on_surface",
]

MODES = ("cut", "band")
#: Loops whose length is within this fraction of the longest loop count as tied; the tie is
#: broken by the distance to the internal reference point (METHOD.md 1a).
TIE_FRACTION = 0.01
#: Band mode: consecutive contour points may be at most this many mean lengths of the mesh
#: edges the sphere crosses apart; a larger gap means the band is broken (too thin).
MAX_GAP_EDGES = 3.0
# Reference points farther than this from the origin (mm) are certainly a units or frame mistake,
# and squaring them would lose the precision the exact cut needs.
_MAX_COORDINATE_MM = 1e7


@dataclass(frozen=True, eq=False)
class Contour:
    """A contour on the liver surface.

    Attributes
    ----------
    points : (m, 3) float ndarray
        Ordered points in mm; closed implicitly (the first point is not repeated).
    closed : bool
        True when the points form a closed loop.
    length_mm : float
        Length of the polyline (closing segment included when closed).
    other_loops : tuple of (k, 3) float ndarrays
        The loops and open fragments that were not chosen (artefacts, for display).
    sphere_center : (3,) float ndarray or None
        Centre of the cutting sphere (the external point), for spherical contours.
    sphere_radius_mm : float or None
        Radius of the cutting sphere ``|P_I - P_E|``, for spherical contours.
    """

    points: np.ndarray
    closed: bool
    length_mm: float
    other_loops: tuple = ()
    sphere_center: np.ndarray | None = None
    sphere_radius_mm: float | None = None

    def __post_init__(self) -> None:
        self.points.setflags(write=False)
        for loop in self.other_loops:
            loop.setflags(write=False)
        if self.sphere_center is not None:
            self.sphere_center.setflags(write=False)


def _polyline_length(points: np.ndarray, closed: bool = True) -> float:
    ends = np.roll(points, -1, axis=0) if closed else points[1:]
    starts = points if closed else points[:-1]
    return float(np.linalg.norm(ends - starts, axis=1).sum())


def _mesh_arrays(liver) -> tuple[np.ndarray, np.ndarray]:
    if not isinstance(liver, vtkPolyData):
        raise InputError(f"the liver must be a vtkPolyData surface, got {type(liver).__name__}")
    points, triangles = points_of(liver), triangles_of(liver)
    if len(triangles) == 0:
        raise InputError("the liver surface has no triangles: give a closed liver surface mesh")
    return points, triangles


def _reference_point(value, name: str) -> np.ndarray:
    try:
        point = np.array(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise InputError(f"the {name} must be three numbers (x, y, z) in mm, got {value!r}") from None
    if point.shape != (3,):
        raise InputError(f"the {name} must be three numbers (x, y, z) in mm, got {value!r}")
    if not np.all(np.isfinite(point)) or np.max(np.abs(point)) > _MAX_COORDINATE_MM:
        raise InputError(
            f"the {name} {tuple(point)} is not a finite position within {_MAX_COORDINATE_MM:g} mm "
            "of the origin: place it again near the liver (check the units and the frame)"
        )
    return point


def initial_reference_points(liver, tumours, *, view_up=(0, 0, 1), view_direction=(0, 1, 0)):
    """Initial internal and external reference points (METHOD.md 1a, the paper's placement).

    ``P_I = (C_t + C_l) / 2`` with ``C_l`` the liver's and ``C_t`` the tumours' centre of
    mass (several tumours: volume-weighted). With ``V_nd = view_up x view_direction`` and
    ``V_c = C_t - C_l``, ``alpha = angle(V_c, V_nd)``; ``P_E = C_t - l unit(V_nd)`` when
    ``alpha >= pi / 2``, else ``P_E = C_t + l unit(V_nd)``: the external point lies on the
    tumour's side of the liver, ``l`` away from the tumour, with ``l`` the extent of the
    liver's bounding box along the world x (left-right) axis, so it starts outside the liver.
    A tumour at the liver's centre of mass (``V_c . V_nd`` within 1e-9 of ``l``) counts as
    ``alpha = pi / 2``.

    Parameters
    ----------
    liver : vtkPolyData
        Closed liver surface.
    tumours : vtkPolyData or sequence of vtkPolyData
        Closed tumour surface(s), at least one.
    view_up : (3,) floats
        The camera's up vector ``V_n``.
    view_direction : (3,) floats
        The camera's direction of projection ``V_d`` (from the camera position to the focal
        point). The defaults are an anterior view in LPS: up = superior (+z), looking
        posterior (+y); then ``V_nd = -x`` (patient right). Slicer cameras are in RAS:
        convert both vectors to the meshes' frame before calling.

    Returns
    -------
    (p_internal, p_external) : two (3,) float ndarrays in mm.
    """
    _mesh_arrays(liver)
    if isinstance(tumours, vtkPolyData):
        tumours = [tumours]
    tumours = list(tumours)
    if not tumours:
        raise InputError("no tumour given: the reference points are placed from at least one tumour")
    if not all(isinstance(tumour, vtkPolyData) and tumour.GetNumberOfPoints() for tumour in tumours):
        raise InputError("every tumour must be a vtkPolyData surface with points: check the tumour inputs")
    up = _reference_point(view_up, "camera up vector")
    direction = _reference_point(view_direction, "camera direction of projection")
    side = np.cross(up, direction)
    if not np.linalg.norm(side) > 1e-9 * np.linalg.norm(up) * np.linalg.norm(direction):
        raise InputError(
            "the camera up vector and direction of projection are parallel (or zero): fix the view"
        )
    side /= np.linalg.norm(side)

    centres = np.array([centre_of_mass(t) for t in tumours])
    volumes = np.array([enclosed_volume_mm3(t) for t in tumours])
    weights = volumes if volumes.sum() > 0 else np.ones(len(tumours))
    tumour_centre = weights @ centres / weights.sum()
    liver_centre = centre_of_mass(liver)
    bounds = liver.GetBounds()
    extent = bounds[1] - bounds[0]
    towards_tumour = tumour_centre - liver_centre
    # alpha >= pi/2 exactly when cos(alpha) <= 0; a component below rounding of the liver's
    # size counts as zero, so a tumour at the liver's centre is always treated alike.
    sign = 1.0 if np.dot(towards_tumour, side) > 1e-9 * max(extent, 1.0) else -1.0
    p_internal = 0.5 * (tumour_centre + liver_centre)
    p_external = tumour_centre + sign * extent * side
    return p_internal, p_external


def _sphere(p_internal, p_external) -> tuple[np.ndarray, float]:
    p_internal = _reference_point(p_internal, "internal reference point")
    center = _reference_point(p_external, "external reference point")
    radius = float(np.linalg.norm(p_internal - center))
    if not radius > 0:
        raise InputError("the internal and external reference points coincide: move one of them")
    return center, radius


def _miss(center, radius) -> InputError:
    return InputError(
        f"the sphere around the external point (radius {radius:.1f} mm) does not meet the liver "
        "surface: move the external point closer to the liver, or the internal point inside it"
    )


def _edge_sphere_points(inner, outer, center, radius) -> np.ndarray:
    """Exact crossing of segments (inner inside the sphere, outer not) with the sphere.

    Solves ``|inner + s (outer - inner) - center|^2 = radius^2`` for the root in [0, 1]:
    ``A s^2 + 2 B s + C = 0`` with ``C < 0``, so the roots have opposite signs and the
    positive one, ``(D - B) / A = -C / (B + D)`` with ``D = sqrt(B^2 - A C)``, is taken in
    the form that avoids cancellation.
    """
    direction = outer - inner
    offset = inner - center
    a = np.einsum("ij,ij->i", direction, direction)
    b = np.einsum("ij,ij->i", offset, direction)
    c = np.einsum("ij,ij->i", offset, offset) - radius**2
    root = np.sqrt(b * b - a * c)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(b > 0, -c / (b + root), (root - b) / a)
    return inner + np.clip(s, 0.0, 1.0)[:, None] * direction


def _order_paths(n_nodes: int, links: np.ndarray) -> tuple[list[np.ndarray], list[bool]]:
    """Split a graph of maximum degree 2 into ordered paths and cycles.

    A depth-first traversal of a cycle or path visits it in order; one traversal from an
    added root linked to one start node per component (an end node for paths) orders all
    components at once, each contiguous in the preorder.
    """
    degree = np.bincount(links.ravel(), minlength=n_nodes)
    graph = scipy.sparse.coo_matrix(
        (np.ones(len(links)), (links[:, 0], links[:, 1])), shape=(n_nodes, n_nodes)
    )
    n_components, label = connected_components(graph, directed=False)
    open_component = np.zeros(n_components, dtype=bool)
    open_component[label[degree < 2]] = True
    # Start each component at its smallest node, or at an end node for open paths.
    preference = np.where(degree < 2, -1, 0) * n_nodes + np.arange(n_nodes)
    by_component = np.lexsort((preference, label))
    starts = by_component[np.unique(label[by_component], return_index=True)[1]]
    root = n_nodes
    rows = np.concatenate([links[:, 0], links[:, 1], np.full(len(starts), root)])
    cols = np.concatenate([links[:, 1], links[:, 0], starts])
    rooted = scipy.sparse.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(n_nodes + 1, n_nodes + 1))
    order = depth_first_order(rooted, root, directed=True, return_predecessors=False)[1:]
    breaks = np.flatnonzero(np.diff(label[order])) + 1
    paths = np.split(order, breaks)
    return paths, [not open_component[label[path[0]]] for path in paths]


def _dedupe_cyclic(points: np.ndarray, closed: bool) -> np.ndarray:
    """Drop points equal to their predecessor (a mesh vertex lying exactly on the sphere)."""
    previous = np.roll(points, 1, axis=0)
    keep = np.any(points != previous, axis=1)
    if not closed:
        keep[0] = True
    keep[0] |= not keep.any()
    return points[keep]


def _orient(loop: np.ndarray, center: np.ndarray) -> np.ndarray:
    """Counter-clockwise seen from outside the sphere (vector area pointing away from P_E)."""
    centroid = loop.mean(axis=0)
    relative = loop - centroid
    area = np.cross(relative, np.roll(relative, -1, axis=0)).sum(axis=0)
    return loop[::-1].copy() if np.dot(area, centroid - center) < 0 else loop


def _cut_loops(points, triangles, center, radius):
    """Ordered loops of the exact sphere / mesh intersection: (loops, closed flags, non-manifold)."""
    offset = points - center
    inside = np.einsum("ij,ij->i", offset, offset) < radius**2
    triangle_inside = inside[triangles]
    count = triangle_inside.sum(axis=1)
    crossed = (count == 1) | (count == 2)
    if not crossed.any():
        return [], [], False
    corners = triangles[crossed]
    corner_inside = triangle_inside[crossed]
    following = np.roll(corners, -1, axis=1)
    # Every crossed triangle has exactly two edges whose ends are on opposite sides.
    crossing = corner_inside != np.roll(corner_inside, -1, axis=1)
    low, high = np.minimum(corners, following), np.maximum(corners, following)
    keys = (low * len(points) + high)[crossing].reshape(-1, 2)
    edge_keys, links = np.unique(keys, return_inverse=True)
    links = links.reshape(-1, 2)
    low, high = np.divmod(edge_keys, len(points))
    low_inside = inside[low]
    inner = np.where(low_inside, low, high)
    outer = np.where(low_inside, high, low)
    crossing_points = _edge_sphere_points(points[inner], points[outer], center, radius)
    if np.bincount(links.ravel(), minlength=len(edge_keys)).max() > 2:
        return [], [], True
    paths, closed = _order_paths(len(edge_keys), links)
    loops = [_dedupe_cyclic(crossing_points[path], flag) for path, flag in zip(paths, closed)]
    return loops, closed, False


def _choose(loops, closed, center, p_internal, radius, *, fragment_hint: str) -> tuple[np.ndarray, tuple]:
    """The main loop (longest closed; near-ties: nearest to P_I) and the rest (METHOD.md 1a)."""
    candidates = [i for i, (loop, flag) in enumerate(zip(loops, closed)) if flag and len(loop) >= 3]
    if not candidates:
        raise InputError(
            f"the sphere (radius {radius:.1f} mm) meets the liver surface only in open fragments, "
            f"not in a closed loop: {fragment_hint}"
        )
    lengths = np.array([_polyline_length(loops[i]) for i in candidates])
    tied = [i for i, length in zip(candidates, lengths) if length >= (1.0 - TIE_FRACTION) * lengths.max()]
    distances = [np.min(np.linalg.norm(loops[i] - p_internal, axis=1)) for i in tied]
    main = tied[int(np.argmin(distances))]
    loop = _orient(loops[main], center)
    if len(loop) < MIN_POINTS:
        raise InputError(
            f"the contour has only {len(loop)} points; smoothing it needs at least {MIN_POINTS}: "
            "move the external point so the sphere cuts more of the liver, or use a finer mesh"
        )
    others = tuple(np.asarray(loops[i]) for i in range(len(loops)) if i != main)
    return loop, others


def _mean_edge_mm(points: np.ndarray, triangles: np.ndarray) -> float:
    return float(np.linalg.norm(points[np.roll(triangles, -1, axis=1)] - points[triangles], axis=2).mean())


def spherical_contour(
    liver, p_internal, p_external, *, mode: str = "cut", thickness_mm: float | None = None, near=None
) -> Contour:
    """The liver surface cut by the sphere centred at ``P_E`` through ``P_I`` (METHOD.md 1a).

    Parameters
    ----------
    liver : vtkPolyData
        Closed triangulated liver surface (mm).
    p_internal, p_external : (3,) array_like of float
        Internal and external reference points (mm, the mesh's frame). The sphere has
        centre ``p_external`` and radius ``|p_internal - p_external|``.
    mode : {"cut", "band"}
        ``"cut"``: exact intersection of the sphere with the triangles; each contour point
        is where a mesh edge crosses the sphere (the quadratic solved per edge), so it lies
        on the sphere and on the mesh to rounding. ``"band"``: the paper's Algorithm 1, the
        mesh vertices with ``| |P - P_E| - radius | < thickness_mm``, ordered by angle
        about their centroid in their best-fit plane (falling back, where that order has a
        gap, to the order of their nearest points along the exact cut).
    thickness_mm : float, optional
        Band half-width ``k`` (mode "band" only); default half the mean length of the mesh
        edges the sphere crosses. Consecutive band points farther apart than
        :data:`MAX_GAP_EDGES` such mean edge lengths make a loop a broken fragment. A band
        loop zigzags across the band, so its length exceeds the cut's; between loops of
        similar length the two modes may choose differently.
    near : (3,) array_like of float, optional
        The point that breaks ties between loops of nearly equal length (default
        ``p_internal``). :func:`liverplan.plan_resection` passes the tumours' centre, so
        that the contour depends on the sphere only, not on where P_I lies on it.

    Returns
    -------
    Contour
        The main loop (the longest closed loop; loops within :data:`TIE_FRACTION` of it are
        tied and the one nearest to ``near`` wins), counter-clockwise seen from outside
        the sphere; the other loops and fragments in ``other_loops``.

    Raises
    ------
    InputError
        Non-finite reference points, the sphere misses the liver, only open fragments,
        a non-manifold cut, or a main loop with fewer points than EFA needs.
    """
    if mode not in MODES:
        raise InputError(f"mode must be one of {MODES}, got {mode!r}")
    if mode == "cut" and thickness_mm is not None:
        raise InputError("thickness_mm applies to mode 'band' only: leave it out for mode 'cut'")
    center, radius = _sphere(p_internal, p_external)
    p_internal = _reference_point(p_internal, "internal reference point")
    points, triangles = _mesh_arrays(liver)
    if mode == "band":
        loops, closed = _band_loops(points, triangles, center, radius, thickness_mm)
        hint = "increase thickness_mm, or close the holes of the liver surface"
    else:
        loops, closed, non_manifold = _cut_loops(points, triangles, center, radius)
        if non_manifold or not all(closed):
            # Unmerged duplicate vertices split loops into fragments: retry on a cleaned mesh.
            points, triangles = _mesh_arrays(clean_triangulate(liver))
            loops, closed, non_manifold = _cut_loops(points, triangles, center, radius)
        if non_manifold:
            raise InputError(
                "the sphere crosses an edge shared by more than two triangles (the liver surface "
                "is not a manifold there): repair the liver surface"
            )
        hint = "close the holes of the liver surface, or move the external point"
    if not loops:
        raise _miss(center, radius)
    tie_point = p_internal if near is None else _reference_point(near, "tie-break point")
    loop, others = _choose(loops, closed, center, tie_point, radius, fragment_hint=hint)
    return Contour(
        points=np.ascontiguousarray(loop),
        closed=True,
        length_mm=_polyline_length(loop),
        other_loops=others,
        sphere_center=center.copy(),
        sphere_radius_mm=radius,
    )


def _band_loops(points, triangles, center, radius, thickness_mm):
    """Algorithm 1's band of vertices, grouped into loops and ordered along each loop."""
    signed = np.linalg.norm(points - center, axis=1) - radius
    inside = signed < 0
    edges = np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]])
    crossing = edges[inside[edges[:, 0]] != inside[edges[:, 1]]]
    # The mesh's edge length where the sphere crosses it (meshes are often finer elsewhere).
    local_edge = (
        float(np.linalg.norm(points[crossing[:, 0]] - points[crossing[:, 1]], axis=1).mean())
        if len(crossing)
        else _mean_edge_mm(points, triangles)
    )
    if thickness_mm is None:
        thickness_mm = 0.5 * local_edge
    if not (isinstance(thickness_mm, (int, float)) and np.isfinite(thickness_mm) and thickness_mm > 0):
        raise InputError(f"thickness_mm must be a positive number of mm, got {thickness_mm!r}")
    selected = np.flatnonzero(np.abs(signed) < thickness_mm)
    if len(selected) == 0:
        return [], []
    # Group the band by mesh connectivity along the triangles the sphere crosses, plus the
    # edges between band vertices: two loops close in space but apart on the surface (two
    # lobes either side of a groove) stay apart unless the band itself joins them.
    count = inside[triangles].sum(axis=1)
    crossed = triangles[(count == 1) | (count == 2)]
    in_band = np.zeros(len(points), dtype=bool)
    in_band[selected] = True
    edges = np.concatenate(
        [edges[in_band[edges[:, 0]] & in_band[edges[:, 1]]], crossed[:, [0, 1]], crossed[:, [1, 2]]]
    )
    graph = scipy.sparse.coo_matrix(
        (np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(len(points),) * 2
    )
    label = connected_components(graph, directed=False)[1][selected]
    by_label = np.argsort(label, kind="stable")
    groups = np.split(selected[by_label], np.flatnonzero(np.diff(label[by_label])) + 1)
    max_gap = MAX_GAP_EDGES * local_edge
    loops, closed, cut = [], [], None
    for group in groups:  # one per loop on the surface, not per point
        loop = _angular_order(points[group])
        if _max_gap(loop) > max_gap:
            if cut is None:
                cut = _cut_loops(points, triangles, center, radius)[0]
            loop = _order_along(points[group], cut)
        loops.append(loop)
        closed.append(len(loop) >= 3 and _max_gap(loop) <= max_gap)
    return loops, closed


def _max_gap(loop: np.ndarray) -> float:
    return float(np.linalg.norm(np.roll(loop, -1, axis=0) - loop, axis=1).max()) if len(loop) > 1 else np.inf


def _angular_order(cluster: np.ndarray) -> np.ndarray:
    """Sort points by angle about their centroid in their best-fit (least-squares) plane."""
    relative = cluster - cluster.mean(axis=0)
    if len(cluster) < 3:
        return cluster
    basis = np.linalg.svd(relative, full_matrices=False)[2][:2]
    u, v = (relative @ basis.T).T
    return cluster[np.argsort(np.arctan2(v, u), kind="stable")]


def _order_along(cluster: np.ndarray, cut_loops: list[np.ndarray]) -> np.ndarray:
    """Sort points by the position (loop, arc length) of their nearest exact-cut point."""
    if not cut_loops:
        return cluster
    stacked = np.concatenate(cut_loops)
    loop_id = np.repeat(np.arange(len(cut_loops)), [len(loop) for loop in cut_loops])
    position = np.concatenate([np.arange(len(loop)) for loop in cut_loops])
    nearest = cKDTree(stacked).query(cluster)[1]
    return cluster[np.lexsort((position[nearest], loop_id[nearest]))]


def _closest_points_on_triangles(queries, a, b, c) -> np.ndarray:
    """Closest point of each triangle (a[i], b[i], c[i]) to queries[i], vectorised.

    The projection onto the plane when it falls inside the triangle, else the closest of
    the three edges' clamped projections (Ericson, Real-Time Collision Detection, 5.1.5).
    """
    candidates = [_closest_on_segments(queries, p, q) for p, q in ((a, b), (b, c), (c, a))]
    ab, ac = b - a, c - a
    normal = np.cross(ab, ac)
    norm2 = np.einsum("ij,ij->i", normal, normal)
    with np.errstate(divide="ignore", invalid="ignore"):
        height = np.einsum("ij,ij->i", queries - a, normal) / norm2
        foot = queries - height[:, None] * normal
        w_b = np.einsum("ij,ij->i", np.cross(foot - a, ac), normal) / norm2
        w_c = np.einsum("ij,ij->i", np.cross(ab, foot - a), normal) / norm2
    inside = (norm2 > 0) & (w_b >= 0) & (w_c >= 0) & (w_b + w_c <= 1)
    candidates.append(np.where(inside[:, None], foot, np.inf))
    stacked = np.stack(candidates)  # (4, n, 3)
    distances = np.linalg.norm(stacked - queries, axis=2)
    return stacked[np.argmin(distances, axis=0), np.arange(len(queries))]


def _closest_on_segments(queries, p, q) -> np.ndarray:
    direction = q - p
    length2 = np.einsum("ij,ij->i", direction, direction)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.einsum("ij,ij->i", queries - p, direction) / length2
    s = np.clip(np.nan_to_num(s), 0.0, 1.0)
    return p + s[:, None] * direction


def _project_to_surface(points, triangles, queries) -> np.ndarray:
    """Closest surface point of each query (exact, vectorised over candidate triangles).

    The closest triangle has all its vertices within ``d0 + L`` of the query (``d0`` the
    nearest-vertex distance, ``L`` the longest mesh edge): only triangles touching such
    vertices are examined, each once (through its first corner inside that ball).
    """
    tree = cKDTree(points)
    reach = (
        tree.query(queries)[0]
        + np.linalg.norm(points[np.roll(triangles, -1, 1)] - points[triangles], axis=2).max()
    )
    neighbours = tree.query_ball_point(queries, reach * (1 + 1e-9))
    counts = np.fromiter(map(len, neighbours), dtype=np.int64, count=len(queries))
    vertices = np.concatenate(neighbours).astype(np.int64)
    query_of_vertex = np.repeat(np.arange(len(queries)), counts)
    # Corners around each vertex (CSR by vertex), expanded to (query, corner) pairs.
    corner_order = np.argsort(triangles.ravel(), kind="stable")
    starts = np.searchsorted(triangles.ravel()[corner_order], np.arange(len(points) + 1))
    fan_sizes = starts[vertices + 1] - starts[vertices]
    pair_query = np.repeat(query_of_vertex, fan_sizes)
    within = np.arange(fan_sizes.sum()) - np.repeat(np.cumsum(fan_sizes) - fan_sizes, fan_sizes)
    pair_triangle, pair_corner = np.divmod(corner_order[np.repeat(starts[vertices], fan_sizes) + within], 3)
    corners = points[triangles[pair_triangle]]
    pair_points = queries[pair_query]
    in_ball = np.linalg.norm(corners - pair_points[:, None], axis=2) <= reach[pair_query, None]
    in_ball[np.arange(len(pair_corner)), pair_corner] = True
    unique = np.argmax(in_ball, axis=1) == pair_corner
    pair_query, corners, pair_points = pair_query[unique], corners[unique], pair_points[unique]
    closest = _closest_points_on_triangles(pair_points, corners[:, 0], corners[:, 1], corners[:, 2])
    distance = np.linalg.norm(closest - pair_points, axis=1)
    best = np.lexsort((distance, pair_query))
    first = best[np.searchsorted(pair_query[best], np.arange(len(queries)))]
    return closest[first]


def closed_curve_on_surface(liver, control_points, *, samples: int = 200) -> Contour:
    """A smooth closed curve through control points, kept on the liver surface (METHOD.md 1b).

    A periodic cubic spline (scipy ``CubicSpline``, ``bc_type="periodic"``) through the
    control points in their order, parametrised by cumulative chord length, is sampled at
    ``samples`` equally spaced parameter values; each sample is moved to the closest point
    of the liver surface.

    Parameters
    ----------
    liver : vtkPolyData
        Triangulated liver surface (mm).
    control_points : (n, 3) array_like of float
        Ordered control points (mm), closed implicitly; at least 3 distinct.
    samples : int
        Number of curve samples (at least :data:`liverplan.kernels.efa.MIN_POINTS`).

    Returns
    -------
    Contour with ``closed=True`` and no sphere.
    """
    control = as_points(control_points, "control points")
    points, triangles = _mesh_arrays(liver)
    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or samples < MIN_POINTS:
        raise InputError(f"samples must be an integer of at least {MIN_POINTS}, got {samples!r}")
    control = _dedupe_cyclic(control, closed=True)
    distinct = len(np.unique(control, axis=0))
    if distinct < 3:
        raise InputError(
            f"a closed curve needs at least 3 distinct control points, got {distinct}: "
            "place more points on the liver surface"
        )
    closed_control = np.vstack([control, control[:1]])
    chord = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(closed_control, axis=0), axis=1))])
    spline = CubicSpline(chord, closed_control, bc_type="periodic")
    curve = spline(np.arange(int(samples)) * (chord[-1] / samples))
    on_surface = _dedupe_cyclic(_project_to_surface(points, triangles, curve), closed=True)
    return Contour(
        points=np.ascontiguousarray(on_surface),
        closed=True,
        length_mm=_polyline_length(on_surface),
    )
