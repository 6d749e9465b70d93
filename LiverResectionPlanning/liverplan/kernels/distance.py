"""Exact distances between points and closed triangle surfaces, and mesh helpers.

Signed distances are VTK's (vtkImplicitPolyDataDistance: a cell locator's exact closest
point on the triangles, signed by the angle-weighted pseudonormal, Baerentzen and Aanaes
2005), negative inside. :class:`ClosedSurface` adds the cheap bounds that let callers
evaluate only the points that matter (docs/algorithms.md, "Safety margins"): the nearest
vertex distance ``d_v`` (a KD-tree) and ``h``, the largest distance from a point of a
triangle to its nearest corner, give ``d_v - h <= d <= d_v``; :func:`lower_bounds` gives
them for many points at once, querying few of them.
"""

from __future__ import annotations

import atexit
import threading
from collections import OrderedDict
from contextlib import contextmanager

import numpy as np
from scipy.spatial import cKDTree
from vtkmodules.util import numpy_support
from vtkmodules.vtkCommonCore import vtkDoubleArray
from vtkmodules.vtkCommonDataModel import vtkPolyData
from vtkmodules.vtkFiltersCore import vtkClipPolyData, vtkImplicitPolyDataDistance, vtkTriangleFilter

from ..errors import InputError
from .distance_grid import BoundGrid, BoxBounds, nearest_vertices_lower, vertex_corner_bounds
from .geometry import as_points, clean_triangulate, points_of, triangles_of

__all__ = ["ClosedSurface", "closed_surface", "signed_distances", "clip_inside"]

#: Closed surfaces kept by :func:`closed_surface` (the liver, tumours and vessels of a
#: case or two: what does not change while a surgeon edits a plan).
CLOSED_SURFACE_CACHE_SIZE = 16
_closed_surfaces: OrderedDict = OrderedDict()
_closed_surfaces_lock = threading.Lock()  # the evaluation's two threads both look up
# Cached VTK objects go before the interpreter tears VTK down (their order there is undefined).
atexit.register(_closed_surfaces.clear)


def triangle_mesh(polydata, what: str) -> tuple[vtkPolyData, np.ndarray, np.ndarray]:
    if not isinstance(polydata, vtkPolyData):
        raise InputError(f"{what} must be a vtkPolyData triangle mesh, got {type(polydata).__name__}")
    try:
        triangles = triangles_of(polydata)
    except InputError:
        polydata = clean_triangulate(polydata)
        triangles = triangles_of(polydata)
    points = points_of(polydata)
    if len(triangles) == 0:
        raise InputError(f"{what} has no triangles")
    if not np.all(np.isfinite(points)):
        raise InputError(f"{what} has NaN or infinite coordinates")
    return polydata, points, triangles


def _closed_mesh(polydata, what: str) -> tuple[vtkPolyData, np.ndarray, np.ndarray, np.ndarray]:
    """A closed triangle mesh: the mesh, its points, triangles and unique edges."""
    polydata, points, triangles = triangle_mesh(polydata, what)
    keys, counts, base = _edge_keys(triangles)
    if np.any(counts != 2):
        raise InputError(
            f"{what} is not a closed surface (it has holes or non-manifold edges): close or remesh it"
        )
    return polydata, points, triangles, np.stack(np.divmod(keys, base), axis=1)


def mesh_list(meshes, what: str) -> list:
    if isinstance(meshes, vtkPolyData):
        return [meshes]
    try:
        return list(meshes)
    except TypeError:
        raise InputError(
            f"{what} must be a vtkPolyData or a list of them, got {type(meshes).__name__}"
        ) from None


def _implicit_distance(polydata: vtkPolyData) -> vtkImplicitPolyDataDistance:
    distance = vtkImplicitPolyDataDistance()
    distance.SetInput(polydata)
    return distance


def exact_signed(distance: vtkImplicitPolyDataDistance, points: np.ndarray) -> np.ndarray:
    """Exact signed distances of points (negative inside), one C++ loop."""
    if len(points) == 0:
        return np.zeros(0)
    values = vtkDoubleArray()
    distance.FunctionValue(numpy_support.numpy_to_vtk(np.ascontiguousarray(points), deep=True), values)
    return numpy_support.vtk_to_numpy(values).astype(np.float64, copy=True)


def _corner_bound(points: np.ndarray, triangles: np.ndarray) -> float:
    """Largest distance from a point of a triangle to its nearest corner.

    At most the circumradius (the circumcentre is the farthest point from the corners
    when inside) and at most the longest edge (the triangle's diameter).
    """
    a, b, c = (points[triangles[:, k]] for k in range(3))
    ab, bc, ca = (np.linalg.norm(u, axis=1) for u in (b - a, c - b, a - c))
    twice_area = np.linalg.norm(np.cross(b - a, c - a), axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        circumradius = np.where(twice_area > 0, ab * bc * ca / (2.0 * twice_area), np.inf)
    return float(np.max(np.minimum(circumradius, np.maximum(np.maximum(ab, bc), ca)))) * (1 + 1e-9)


#: The evaluation of a surface from which its bound grid is built and used (ClosedSurface.grid).
GRID_FROM_EVALUATION = 2
_evaluations = [0]  # evaluations begun so far
_evaluation = [None]  # the one running (None: none)


@contextmanager
def evaluating():
    """One evaluation of a plan (a context manager, or a decorator of the function that
    evaluates): the surfaces it looks up (:func:`closed_surface`) count it, and those
    evaluated a second time build their bound grids (:attr:`ClosedSurface.grid`).
    Look-ups outside an evaluation (a proposal's screening, the report) do not count."""
    with _closed_surfaces_lock:
        _evaluations[0] += 1
        _evaluation[0] = _evaluations[0]
    try:
        yield
    finally:
        _evaluation[0] = None


class ClosedSurface:
    """A closed mesh with the structures the bounds need."""

    def __init__(self, polydata, what: str) -> None:
        self.polydata, self.points, self.triangles, self.edges = _closed_mesh(polydata, what)
        self.tree = cKDTree(self.points)
        self.corner_bound = _corner_bound(self.points, self.triangles)
        # The corner bound of each vertex's own triangles, and 0 for the tree's "no vertex".
        self.vertex_slack = np.append(vertex_corner_bounds(self.points, self.triangles), 0.0)
        self.low, self.high = self.points.min(axis=0), self.points.max(axis=0)
        self.distance = _implicit_distance(self.polydata)
        corners = self.points[self.triangles]
        self.triangle_centroids = corners.mean(axis=1)
        self.triangle_radius = float(np.linalg.norm(corners - self.triangle_centroids[:, None], axis=2).max())
        edge_vectors = self.points[self.edges[:, 1]] - self.points[self.edges[:, 0]]
        self.longest_edge = float(np.linalg.norm(edge_vectors, axis=1).max())
        self._grid: BoundGrid | None = None
        self._grid_lock = threading.Lock()
        self._box = BoxBounds(self.low, self.high)
        #: Evaluations (:func:`begin_evaluation`) that looked this surface up, and the last.
        self.evaluations, self._last_evaluation = 0, None

    @property
    def grid(self) -> BoundGrid | BoxBounds:
        """The surface's :class:`~liverplan.kernels.distance_grid.BoundGrid` (proven lower
        bounds and signs at grid nodes) once the surface is evaluated again (its second
        evaluation: a drag's), else what its box proves (:class:`BoxBounds`).

        The grid costs 0.1-0.6 s per surface of liver-case-a (docs/performance.md), more
        than it saves in one evaluation: a plan made once (the command line) never builds
        it, re-evaluations build it once and keep it with the surface. Both give proven
        bounds and signs, so the results are the same either way.
        """
        if self._grid is None and self.evaluations < GRID_FROM_EVALUATION:
            return self._box
        return self.bound_grid()

    def bound_grid(self) -> BoundGrid:
        """The surface's bound grid, built now if it is not yet."""
        with self._grid_lock:  # stages running in parallel may ask for it at once
            if self._grid is None:
                self._grid = BoundGrid(self.points, self.triangles, lambda p: exact_signed(self.distance, p))
            return self._grid

    def note_evaluation(self, evaluation: int | None) -> None:
        if evaluation is not None and evaluation != self._last_evaluation:
            self.evaluations, self._last_evaluation = self.evaluations + 1, evaluation

    def box_distance(self, points: np.ndarray) -> np.ndarray:
        """Distance of points to the mesh's bounding box (0 inside): a lower bound."""
        return self._box.lower(points)

    def bounds(self, points: np.ndarray, *, beyond: float = np.inf) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper bounds of the unsigned distance of points to the surface.

        With ``beyond``, points provably farther than it get both bounds equal to it (the
        KD-tree search then stops early: far queries are the slow ones). The lower bound is
        ``d_v - h``; :meth:`local_lower` is tighter and dearer.
        """
        # One thread: the caller's other stages run beside it (pipeline._evaluate).
        if np.isfinite(beyond):
            upper, _ = self.tree.query(points, distance_upper_bound=beyond + self.corner_bound)
            far = ~np.isfinite(upper)
            lower = upper - self.corner_bound
            lower[far] = upper[far] = beyond
            return lower, upper
        upper, _ = self.tree.query(points)
        return upper - self.corner_bound, upper

    def local_lower(self, points: np.ndarray, *, beyond: float = np.inf) -> np.ndarray:
        """Lower bounds of the unsigned distance from the nearest vertices' own triangles
        (:func:`~liverplan.kernels.distance_grid.nearest_vertices_lower`): never below
        ``d_v - h`` but where capped at ``beyond``; tighter and dearer than :meth:`bounds`."""
        return nearest_vertices_lower(self.tree, self.vertex_slack, self.corner_bound, points, beyond=beyond)

    def in_box(self, points: np.ndarray) -> np.ndarray:
        return np.all((points >= self.low) & (points <= self.high), axis=1)

    def closest_point(self, point: np.ndarray) -> np.ndarray:
        closest = [0.0, 0.0, 0.0]
        self.distance.EvaluateFunctionAndGetClosestPoint(point, closest)
        return np.array(closest)


def closed_surface(polydata, what: str) -> ClosedSurface:
    """The :class:`ClosedSurface` of a mesh, built once and reused while the mesh is unchanged.

    Keyed by the mesh object and its modification time (``GetMTime``, which covers its
    points and cells), so an edited mesh (``Modified()`` called, as VTK filters and
    ``SetPoints`` do) gets new structures. Its KD-tree and its VTK cell locator (built on
    the first exact distance) are what a re-evaluation after an edit would otherwise
    rebuild each time; the cache keeps the last ``CLOSED_SURFACE_CACHE_SIZE`` meshes.
    """
    if not isinstance(polydata, vtkPolyData):
        return ClosedSurface(polydata, what)  # raises the usual InputError
    key = (id(polydata), polydata.GetMTime())
    with _closed_surfaces_lock:
        entry = _closed_surfaces.get(key)
        if entry is not None and entry[0] is polydata:
            _closed_surfaces.move_to_end(key)
            entry[1].note_evaluation(_evaluation[0])
            return entry[1]
    solid = ClosedSurface(polydata, what)
    with _closed_surfaces_lock:
        solid.note_evaluation(_evaluation[0])
        # The entry holds the mesh, so its id cannot be reused by another object meanwhile.
        _closed_surfaces[key] = (polydata, solid)
        while len(_closed_surfaces) > CLOSED_SURFACE_CACHE_SIZE:
            _closed_surfaces.popitem(last=False)
    return solid


def signed_distances(points, closed_mesh: vtkPolyData, *, band_mm: float | None = None) -> np.ndarray:
    """Exact signed distances of points to a closed triangle mesh (negative inside).

    Parameters
    ----------
    points : (n, 3) array_like
        LPS mm.
    closed_mesh : vtkPolyData
        Closed, consistently oriented triangle surface.
    band_mm : float, optional
        Only distances below this (in absolute value) are needed exactly: points provably
        outside at more than ``band_mm`` get a value that is a lower bound above it.

    Returns
    -------
    (n,) float ndarray, mm.
    """

    points = as_points(points, min_count=0)
    solid = closed_surface(closed_mesh, "the mesh")
    return signed_near(solid, points, band_mm)


def signed_near(
    solid: ClosedSurface,
    points: np.ndarray,
    band_mm: float | None,
    triangles: np.ndarray | None = None,
    *,
    per_vertex_band: bool = False,
    bands: np.ndarray | None = None,
) -> np.ndarray:
    """Signed distances, exact within ``band_mm`` of the surface; elsewhere a value of the
    right sign whose magnitude is a lower bound above ``band_mm``.

    With ``triangles`` (the points are the vertices of a mesh whose longest edge is at
    most ``band_mm``), the sign of a far vertex comes from its mesh neighbours: an edge
    that crosses the surface has both ends within its length of the crossing, so an edge
    with a far end does not cross, and each connected set of far vertices has one sign,
    that of any near vertex next to it. Only the near vertices are evaluated exactly.

    With ``per_vertex_band`` (and ``triangles``), a vertex is near when it is within the
    longest edge of its own triangles, not of the whole mesh: the argument above holds
    edge by edge, so the values are exact at both ends of every edge that crosses the
    surface (what a clip along the surface interpolates), the signs everywhere. A mesh
    with a few long edges (a skirt of 25 mm triangles around 1 mm ones) then needs exact
    distances only within about a small edge of the surface (``band_mm`` is then not used
    beyond being given). ``bands`` (n,) gives those
    per-vertex edges when the caller already has them (:func:`vertex_bands`), for several
    surfaces measured on one mesh.
    """
    if band_mm is None:
        return exact_signed(solid.distance, points)
    if triangles is not None and len(triangles) and per_vertex_band:
        bands = vertex_bands(points, triangles) if bands is None else bands
        return _signed_near_per_vertex(solid, points, triangles, bands)
    if triangles is None or len(triangles) == 0:
        lower, _ = solid.bounds(points)
    else:
        # Just above the band: a lower bound for every far point, and a short search.
        lower, _ = solid.bounds(points, beyond=band_mm * (1 + 1e-9) + 1e-9)
    values = lower.copy()
    if triangles is None or len(triangles) == 0:
        near = lower <= band_mm
        needed = solid.in_box(points) | near
        values[needed] = exact_signed(solid.distance, points[needed])
        return values
    near = lower <= band_mm
    values[near] = exact_signed(solid.distance, points[near])
    return _propagate_signs(solid, points, triangles, values, near, lower)


#: Cell sizes, in vertex bands (median longest edge at a vertex), of the exact samples
#: whose distances bound their neighbours' (:func:`_signed_near_per_vertex`).
SAMPLE_LEVELS = (4.0, 2.0)


#: Cell sizes (mm, coarse to fine) of the representatives whose bounds rule out the
#: points of their cell at once (:func:`lower_bounds`).
CELL_LEVELS_MM = (16.0, 8.0, 4.0)


def lower_bounds(solid: ClosedSurface, points: np.ndarray, needed, *, upper: bool = False):
    """Lower bounds of the unsigned distances of points to a surface, as tight as the
    vertex bounds (:meth:`ClosedSurface.bounds`) wherever they could be at most
    ``needed`` (mm, one value or one per point).

    Most points of a resection surface are far from the liver's boundary, a vessel or a
    tumour, and a KD-tree query per point was most of a re-evaluation's cost. So the
    surface's bound grid (:attr:`ClosedSurface.grid`, one gather) rules out first every
    point it proves farther than it needs; of the others, one point per cell of a coarse
    grid (``CELL_LEVELS_MM``, coarse to fine) is queried and ``d(p) >= d(r) - |p - r|`` (distances are 1-Lipschitz) from its cell's
    representative ``r`` rules out the others of its cell that are provably farther than
    they need; only the points left are queried themselves.

    Returns
    -------
    (n,) float ndarray, mm: at most the distance everywhere; above ``needed`` for every
    point whose vertex bound is. With ``upper``, also the vertex upper bounds ``d_v`` (n,)
    of the points queried themselves (inf for the others and for points with no vertex
    within their need plus ``h``).
    """
    count = len(points)
    needed = np.broadcast_to(np.asarray(needed, dtype=np.float64), (count,))
    lower = solid.grid.lower(points) if count else np.zeros(0)
    highest = np.full(count, np.inf)
    active = np.flatnonzero(lower <= needed)
    for size in CELL_LEVELS_MM:
        if len(active) < 4096:
            break
        cells = np.floor(points[active] / size).astype(np.int64)
        cells -= cells.min(axis=0)
        span = cells.max(axis=0) + 1
        keys = cells[:, 0] + span[0] * (cells[:, 1] + span[1] * cells[:, 2])
        _, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
        representatives = active[first]
        gap = np.linalg.norm(points[active] - points[representatives][inverse], axis=1)
        reach = float(np.max(needed[active] + gap)) * (1 + 1e-9) + 1e-9
        bound, _ = solid.bounds(points[representatives], beyond=reach)
        lower[active] = np.maximum(lower[active], bound[inverse] - gap)
        active = active[lower[active] <= needed[active]]
    if len(active):
        # Most points need a short search; the few with a larger need (long skirt edges)
        # are searched farther again.
        wanted = needed[active]
        short = min(float(wanted.max()), 3.0 * float(np.median(wanted)))
        reach = short * (1 + 1e-9) + 1e-9
        own, high = solid.bounds(points[active], beyond=reach)
        high[(own == reach) & (high == reach)] = np.inf  # nothing within reach: no upper bound
        again = np.flatnonzero((wanted > short) & (own >= short))
        if len(again):
            reach = float(wanted[again].max()) * (1 + 1e-9) + 1e-9
            own[again], high[again] = solid.bounds(points[active[again]], beyond=reach)
            high[again[(own[again] == reach) & (high[again] == reach)]] = np.inf
        lower[active] = np.maximum(own, lower[active])
        highest[active] = high
    lower = np.maximum(lower, 0.0)
    return (lower, highest) if upper else lower


def _signed_near_per_vertex(solid: ClosedSurface, points: np.ndarray, triangles: np.ndarray, band: np.ndarray):
    """:func:`signed_near` with a band per vertex (``band``: the longest edge at each vertex).

    A vertex needs its exact distance only when its lower bound (:func:`lower_bounds`) is
    within its band. The vertex bound ``d_v - h`` takes the mesh's largest triangle for
    ``h`` (4.9 mm on the liver of liver-case-a where the distances are typically within
    0.2 mm of ``d_v``), so it is refined before anything else is evaluated: one vertex per
    cell of a coarse grid (``SAMPLE_LEVELS`` times the median band, coarse to fine) among
    the candidates gets its exact distance, and ``|d(p)| >= |d(s)| - |p - s|`` (distances
    are 1-Lipschitz) from the nearest samples ``s`` bounds the others. Only the candidates
    left within their band are then evaluated: about a third of those the vertex bound
    alone leaves on liver-case-a.
    """
    lower = lower_bounds(solid, points, band)
    typical = float(np.median(band))
    values = lower.copy()
    known = np.zeros(len(points), bool)
    candidates = np.flatnonzero(lower <= band)
    for level in SAMPLE_LEVELS:
        if len(candidates) < 64:
            break
        cells = np.floor(points[candidates] / (level * typical)).astype(np.int64)
        cells -= cells.min(axis=0)
        span = cells.max(axis=0) + 1
        _, first = np.unique(cells[:, 0] + span[0] * (cells[:, 1] + span[1] * cells[:, 2]), return_index=True)
        samples = candidates[first]
        values[samples] = exact_signed(solid.distance, points[samples])
        known[samples] = True
        evaluated = np.flatnonzero(known)
        gap, nearest = cKDTree(points[evaluated]).query(points[candidates], k=min(4, len(evaluated)))
        gap, nearest = gap.reshape(len(candidates), -1), nearest.reshape(len(candidates), -1)
        bound = np.max(np.abs(values[evaluated[nearest]]) - gap, axis=1)
        lower[candidates] = np.maximum(lower[candidates], bound)
        candidates = candidates[~known[candidates] & (lower[candidates] <= band[candidates])]
    values[candidates] = exact_signed(solid.distance, points[candidates])
    known[candidates] = True
    values[~known] = lower[~known]
    return _propagate_signs(solid, points, triangles, values, known, lower)


def _propagate_signs(solid, points, triangles, values, known, lower) -> np.ndarray:
    """Give the vertices without an exact value (``~known``) their sign.

    Every edge with an end that is not known cannot cross the surface (that end's lower
    bound exceeds the edge's length), so each connected set of such vertices has one
    sign: that of a known neighbour, else of one exact evaluation. Vertices outside the
    surface's box are outside; the bound grid (:attr:`ClosedSurface.grid`) proves the
    sign of most others at once, and only the rest go through the mesh's edges.
    ``values`` holds the exact values where known and the magnitude's lower bound
    elsewhere; it is returned signed.
    """
    far = ~known & solid.in_box(points)
    if not far.any():
        return values
    far_index = np.flatnonzero(far)
    _, proven = solid.grid.lower_and_sign(points[far_index])
    signed = far_index[proven != 0]
    values[signed] *= proven[proven != 0]
    known = known.copy()
    known[signed] = True  # their sign is known, which is all the neighbours need
    far[signed] = False
    if not far.any():
        return values
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    # The edges (first ends, second ends: the rows of the three sides, side by side) and
    # which of their ends are far; only edges touching a far vertex matter, and the graph
    # is over the far vertices alone (numbered 0..m-1).
    columns = [np.ascontiguousarray(triangles[:, k]) for k in range(3)]
    first_end, second_end = np.concatenate(columns), np.concatenate(columns[1:] + columns[:1])
    far_first, far_second = far[first_end], far[second_end]
    far_index = np.flatnonzero(far)
    number = np.full(len(points), -1, np.int64)
    number[far_index] = np.arange(len(far_index))
    both = far_first & far_second
    graph = coo_matrix(
        (np.ones(int(both.sum())), (number[first_end[both]], number[second_end[both]])),
        shape=(len(far_index), len(far_index)),
    )
    _, compact = connected_components(graph, directed=False)
    component = np.full(len(points), -1, np.int64)
    component[far_index] = compact
    # The sign of each far component: from a known neighbour, else one exact evaluation.
    sign = np.zeros(len(far_index))  # by component label
    mixed = far_first != far_second
    far_first = far_first[mixed]
    far_end = np.where(far_first, first_end[mixed], second_end[mixed])
    near_end = np.where(far_first, second_end[mixed], first_end[mixed])
    keep = known[near_end]
    labels, first = np.unique(component[far_end[keep]], return_index=True)
    neighbour_sign = np.sign(values[near_end[keep][first]])
    sign[labels] = np.where(neighbour_sign == 0, 1.0, neighbour_sign)
    components = compact
    missing, first_vertex = np.unique(components, return_index=True)
    unsigned = sign[missing] == 0
    if unsigned.any():
        probes = far_index[first_vertex[unsigned]]
        probe_sign = np.sign(exact_signed(solid.distance, points[probes]))
        sign[missing[unsigned]] = np.where(probe_sign == 0, 1.0, probe_sign)
    values[far_index] = sign[components] * lower[far_index]
    return values


def vertex_bands(points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Per vertex, the longest edge of the triangles around it (slightly enlarged), mm."""
    # Coordinate by coordinate: gathering (m, 3, 3) corner arrays is twice as slow.
    x, y, z = (np.ascontiguousarray(points[:, k]) for k in range(3))
    columns = [np.ascontiguousarray(triangles[:, c]) for c in range(3)]
    squared = None
    for a, b in ((0, 1), (1, 2), (2, 0)):
        i, j = columns[a], columns[b]
        edge = (x[j] - x[i]) ** 2 + (y[j] - y[i]) ** 2 + (z[j] - z[i]) ** 2
        squared = edge if squared is None else np.maximum(squared, edge)
    longest = np.sqrt(squared) * (1 + 1e-9)
    band = np.zeros(len(points))
    for column in columns:
        np.maximum.at(band, column, longest)
    return band


def clip_inside(surface: vtkPolyData, closed_mesh: vtkPolyData) -> vtkPolyData:
    """The part of a surface inside a closed mesh (e.g. the resection surface inside the
    liver), cut along the mesh by linear interpolation of the exact signed distance."""
    surface, points, _ = triangle_mesh(surface, "the resection surface")
    solid = closed_surface(closed_mesh, "the liver surface")
    values = signed_near(solid, points, np.inf, triangles_of(surface), per_vertex_band=True)
    return clip_by_values(surface, values)


def longest_edge(surface: vtkPolyData) -> float:
    return longest_edge_of(points_of(surface), triangles_of(surface))


def longest_edge_of(points: np.ndarray, triangles: np.ndarray) -> float:
    if len(triangles) == 0:
        return 0.0
    corners = points[triangles]
    return float(np.max(np.linalg.norm(corners - np.roll(corners, 1, axis=1), axis=2))) * (1 + 1e-9)


def clip_by_values(surface: vtkPolyData, values: np.ndarray) -> vtkPolyData:
    """Keep the part of the surface where the interpolated values are <= 0."""
    copy = vtkPolyData()
    copy.ShallowCopy(surface)
    scalars = numpy_support.numpy_to_vtk(values, deep=True)
    scalars.SetName("_clip_values")
    copy.GetPointData().SetScalars(scalars)
    clip = vtkClipPolyData()
    clip.SetInputData(copy)
    clip.SetValue(0.0)
    clip.InsideOutOn()
    clip.Update()
    triangulate = vtkTriangleFilter()
    triangulate.SetInputConnection(clip.GetOutputPort())
    triangulate.PassLinesOff()
    triangulate.PassVertsOff()
    triangulate.Update()
    output = vtkPolyData()
    output.ShallowCopy(triangulate.GetOutput())
    output.GetPointData().RemoveArray("_clip_values")
    return output


def _edge_keys(triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Undirected edges as integer keys ``low * base + high``: unique keys and their counts."""
    pairs = np.sort(triangles[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    base = int(pairs.max()) + 1
    keys, counts = np.unique(pairs[:, 0] * base + pairs[:, 1], return_counts=True)
    return keys, counts, base


def unique_edges(triangles: np.ndarray) -> np.ndarray:
    """Unique undirected edges (e, 2) of triangles, lower index first."""
    if len(triangles) == 0:
        return np.zeros((0, 2), np.int64)
    keys, _, base = _edge_keys(triangles)
    return np.stack(np.divmod(keys, base), axis=1)


def triangle_areas(points: np.ndarray, triangles: np.ndarray) -> tuple[np.ndarray, float]:
    """Area of each triangle, and the longest edge of the mesh."""
    # Coordinate by coordinate: much faster than gathering (m, 3, 3) corner arrays.
    x, y, z = (np.ascontiguousarray(points[:, k]) for k in range(3))
    i, j, k = (np.ascontiguousarray(triangles[:, c]) for c in range(3))
    ux, uy, uz = x[j] - x[i], y[j] - y[i], z[j] - z[i]
    vx, vy, vz = x[k] - x[i], y[k] - y[i], z[k] - z[i]
    wx, wy, wz = vx - ux, vy - uy, vz - uz
    area = 0.5 * np.sqrt((uy * vz - uz * vy) ** 2 + (uz * vx - ux * vz) ** 2 + (ux * vy - uy * vx) ** 2)
    squared = np.maximum(
        np.maximum(ux * ux + uy * uy + uz * uz, vx * vx + vy * vy + vz * vz), wx * wx + wy * wy + wz * wz
    )
    return area, float(np.sqrt(squared.max())) * (1 + 1e-9) if len(squared) else 0.0
