"""Structured (u, v) grids: Coons patches, Winslow untangling, fold checks, grid meshes.

Shared by :mod:`liverplan.stages.filling` (the grid spanning a contour, METHOD.md section 3) and
:mod:`liverplan.stages.surface` (triangle meshes of sampled surfaces). A grid is an array
``(n1, n2, k)``: point ``[i, j]`` sits at the uniform parameters ``(u_i, v_j)``; chart
grids have k = 2 (or 3 with a height) coordinates, meshes k = 3.

References: S. A. Coons, *Surfaces for computer-aided design of space forms*, MIT 1967;
J. F. Thompson, Z. U. A. Warsi, C. W. Mastin, *Numerical Grid Generation*, 1985, ch. 6
(elliptic grid generation, Winslow's equations).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from scipy.linalg import get_lapack_funcs
from vtkmodules.util import numpy_support
from vtkmodules.vtkCommonCore import (
    VTK_DOUBLE,
    VTK_FLOAT,
    VTK_TYPE_INT32,
    vtkDoubleArray,
    vtkFloatArray,
    vtkIntArray,
    vtkPoints,
)
from vtkmodules.vtkCommonDataModel import vtkCellArray, vtkPolyData

from ..errors import InputError
from .bspline import interpolate_grid
from .geometry import polydata_from_arrays

__all__ = [
    "coons",
    "ring",
    "signed_area",
    "folded_cells",
    "corner_jacobians",
    "is_simple",
    "untangle",
    "grid_triangles",
    "grid_tcoords",
    "grid_mesh",
    "grid_mesh_views",
    "grid_normals",
]

#: Over-relaxation factor of the Winslow sweeps (four-colour Gauss-Seidel; larger factors
#: excite oscillations on badly folded grids) and their limit on the fine grid: on the
#: real contours whose cells still fold at a slit-like notch, the fold repair succeeded
#: from 75 sweeps on (it failed on two of the 48 from 50); each sweep costs 0.2-0.7 ms.
UNTANGLE_RELAXATION = 1.5
UNTANGLE_MAX_SWEEPS = 100
#: Name of the field data array of a grid mesh holding its (count_u, count_v).
GRID_SHAPE_ARRAY = "GridShape"


def coons(c0: np.ndarray, c1: np.ndarray, d0: np.ndarray, d1: np.ndarray) -> np.ndarray:
    """Bilinearly blended Coons patch of four boundary curves sampled at uniform parameters.

    ``G(u, v) = (1-v) c0(u) + v c1(u) + (1-u) d0(v) + u d1(v) - [(1-u)(1-v) P00 + u (1-v) P10
    + (1-u) v P01 + u v P11]`` (Coons 1967; Farin, *Curves and Surfaces for CAGD*, ch. 22).

    Parameters
    ----------
    c0, c1 : (n1, k) float ndarrays
        Curves at v = 0 and v = 1, from u = 0 to u = 1.
    d0, d1 : (n2, k) float ndarrays
        Curves at u = 0 and u = 1, from v = 0 to v = 1; their ends are the corners of c0, c1.

    Returns
    -------
    (n1, n2, k) float64 ndarray whose boundary rows and columns are the curves exactly.
    """
    u = np.linspace(0.0, 1.0, len(c0))[:, None, None]
    v = np.linspace(0.0, 1.0, len(d0))[None, :, None]
    p00, p10, p01, p11 = c0[0], c0[-1], c1[0], c1[-1]
    grid = (
        (1.0 - v) * c0[:, None]
        + v * c1[:, None]
        + (1.0 - u) * d0[None, :]
        + u * d1[None, :]
        - ((1.0 - u) * (1.0 - v) * p00 + u * (1.0 - v) * p10 + (1.0 - u) * v * p01 + u * v * p11)
    )
    grid[:, 0], grid[:, -1], grid[0, :], grid[-1, :] = c0, c1, d0, d1
    return grid


def ring(grid: np.ndarray) -> np.ndarray:
    """Boundary of a grid (n1, n2, k) as a closed polyline, in contour order."""
    return np.concatenate([grid[:-1, 0], grid[-1, :-1], grid[:0:-1, -1], grid[0, :0:-1]])


def signed_area(polygon: np.ndarray) -> float:
    """Shoelace area of a closed 2D polygon (m, 2): positive when counter-clockwise."""
    x, y = polygon[:, 0], polygon[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def folded_cells(flat: np.ndarray) -> int:
    """Cells with fewer than three corner Jacobians of the boundary's orientation.

    A quadrilateral with at most one non-positive corner Jacobian is simple and
    positively oriented (at most one reflex corner); triangulating each such cell through
    its reflex corner gives positive triangles only, so with a simple boundary the grid
    is an embedding: no fold, no self-intersection. ``flat`` is (n1, n2, k >= 2); the
    first two coordinates are used.
    """
    x, y = flat[..., 0], flat[..., 1]
    sign = 1.0 if signed_area(ring(flat[..., :2])) >= 0 else -1.0
    abx, aby = x[1:, :-1] - x[:-1, :-1], y[1:, :-1] - y[:-1, :-1]
    adx, ady = x[:-1, 1:] - x[:-1, :-1], y[:-1, 1:] - y[:-1, :-1]
    bcx, bcy = x[1:, 1:] - x[1:, :-1], y[1:, 1:] - y[1:, :-1]
    dcx, dcy = x[1:, 1:] - x[:-1, 1:], y[1:, 1:] - y[:-1, 1:]
    positive = (
        (sign * (abx * ady - aby * adx) > 0).astype(np.int8)
        + (sign * (abx * bcy - aby * bcx) > 0)
        + (sign * (dcx * bcy - dcy * bcx) > 0)
        + (sign * (dcx * ady - dcy * adx) > 0)
    )
    return int(np.count_nonzero(positive < 3))


def is_simple(polygon: np.ndarray) -> bool:
    """True when no two non-adjacent edges of the closed 2D polygon intersect.

    Only pairs of edges whose bounding boxes overlap are tested exactly (orientation
    signs); the box test is one broadcast comparison of all pairs.
    """
    start = polygon[:, :2]
    end = np.roll(start, -1, axis=0)
    low, high = np.minimum(start, end), np.maximum(start, end)
    count = len(polygon)
    (x_low, y_low), (x_high, y_high) = low.T, high.T
    # (count, count), closed boxes: touching edges are tested too.
    overlap = (x_low[:, None] <= x_high) & (x_low <= x_high[:, None])
    overlap &= (y_low[:, None] <= y_high) & (y_low <= y_high[:, None])
    i, j = np.nonzero(np.triu(overlap, k=2))
    keep = ~((i == 0) & (j == count - 1))
    i, j = i[keep], j[keep]

    def orient(a, b, c):
        return np.sign((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))

    p, q, r, s = start[i], end[i], start[j], end[j]
    crossing = (orient(p, q, r) * orient(p, q, s) < 0) & (orient(r, s, p) * orient(r, s, q) < 0)
    return not bool(np.any(crossing))


def untangle(boundary_of, shape: tuple[int, int], *, start: np.ndarray | None = None) -> np.ndarray:
    """A planar grid spanning given boundary curves, untangled by Winslow's equations.

    Solves ``a x_uu - 2 b x_uv + c x_vv = 0`` with ``a = |x_v|^2``, ``b = x_u . x_v``,
    ``c = |x_u|^2`` (Thompson, Warsi & Mastin 1985, ch. 6), boundary fixed: the inverse of
    a harmonic map onto the parameter square, which never folds on a simply connected
    planar domain (a folded Coons patch of a non-convex contour is the usual start).

    1. The equations are solved to convergence on a coarse grid of at most
       ``WINSLOW_COARSE`` points a side (:func:`winslow_solve`: Picard iteration, each
       step one direct solve of the frozen-coefficient system), from its Coons patch.
       The result is the discrete Winslow solution itself, whatever the start or the
       iteration; it carries the large-scale shape of the grid.
    2. The fine grid is the fine Coons patch plus the coarse correction (Winslow minus
       Coons, zero on the boundary) interpolated by cubic splines in (u, v): the
       boundary stays exactly on the curves, a planar chart stays planar.
    3. Cells still folded (a notch narrower than the coarse cells) are smoothed by
       Winslow sweeps on the fine grid (``_winslow_sweeps``). Any left at a slit-like
       notch are for a local repair (``liverplan.stages.filling``).

    Parameters
    ----------
    boundary_of : callable
        ``boundary_of((n1, n2))`` gives the chart boundary curves (c0, c1, d0, d1) of a
        grid of that shape (as for :func:`coons`), k >= 2 coordinates each.
    shape : (int, int)
        The final grid shape.
    start : (n1, n2, k) float ndarray, optional
        The Coons patch of ``boundary_of(shape)``, when the caller has it already.

    Returns
    -------
    (n1, n2, k) float64 ndarray
        The least folded grid reached (see :func:`folded_cells`). The first two
        coordinates drive the metric; further ones (a height) follow the same equations
        and so become harmonic functions over the planar domain.
    """
    shape = (int(shape[0]), int(shape[1]))
    coarse_shape = (min(shape[0], WINSLOW_COARSE), min(shape[1], WINSLOW_COARSE))
    coarse = coons(*boundary_of(coarse_shape))
    solved = winslow_solve(coarse)
    if coarse_shape == shape:
        flat = solved
    else:
        flat = (coons(*boundary_of(shape)) if start is None else start) + interpolate_grid(
            solved - coarse, shape
        )
        flat[:, 0], flat[:, -1], flat[0, :], flat[-1, :] = boundary_of(shape)
    if folded_cells(flat):
        flat = _winslow_sweeps(flat)
    return flat


#: Largest coarse grid side on which the Winslow equations are solved directly, the
#: relative movement at which the Picard iteration has converged, and its step limit.
WINSLOW_COARSE = 13
WINSLOW_TOLERANCE = 1e-4
WINSLOW_MAX_STEPS = 40


def winslow_solve(flat: np.ndarray, *, tolerance: float = WINSLOW_TOLERANCE) -> np.ndarray:
    """The discrete Winslow grid with the boundary of ``flat`` (n1, n2, k), by Picard iteration.

    Each step freezes the coefficients ``a, b, c`` (central differences, normalised by
    ``a + c``) at the current grid and solves the linear 9-point system of all interior
    points at once (one banded LU, every coordinate a right-hand side), until no point
    moves by more than ``tolerance`` times the grid's extent (or ``WINSLOW_MAX_STEPS``).
    Meant for coarse grids (a few hundred points): the system's layout is cached per shape.
    """
    n1, n2, k = flat.shape
    if n1 < 3 or n2 < 3:
        return flat.copy()
    layout = _winslow_layout(n1, n2)
    band_from, band_to, edge_from, edge_to, interior, boundary, width = layout
    grid = flat.reshape(n1 * n2, k).copy()
    extent = float(np.ptp(flat[..., :2].reshape(-1, 2), axis=0).max())
    values = np.empty((9, n1 - 2, n2 - 2))
    # LAPACK band storage with ``width`` extra rows on top for the LU's fill-in.
    band = np.zeros((3 * width + 1, len(interior)))
    (gbsv,) = get_lapack_funcs(("gbsv",), (band,))
    edge = np.zeros((len(interior), len(boundary)))
    for _ in range(WINSLOW_MAX_STEPS):
        g = grid.reshape(n1, n2, k)
        u = g[2:, 1:-1, :2] - g[:-2, 1:-1, :2]
        v = g[1:-1, 2:, :2] - g[1:-1, :-2, :2]
        a = np.einsum("ijk,ijk->ij", v, v)
        c = np.einsum("ijk,ijk->ij", u, u)
        scale = np.maximum(a + c, 1e-300)
        values[0] = -2.0
        values[1] = values[2] = a / scale
        values[3] = values[4] = c / scale
        values[5] = values[6] = -0.5 * np.einsum("ijk,ijk->ij", u, v) / scale
        values[7] = values[8] = -values[5]
        flat_values = values.ravel()
        band.flat[band_to] = flat_values[band_from]
        edge.flat[edge_to] = flat_values[edge_from]
        _, _, solution, info = gbsv(width, width, band, -(edge @ grid[boundary]))
        if info != 0:  # a singular frozen system (all points of a stencil coincide)
            break
        moved = float(np.abs(solution[:, :2] - grid[interior, :2]).max())
        grid[interior] = solution
        if moved <= tolerance * extent:
            break
    return grid.reshape(n1, n2, k)


@lru_cache(maxsize=16)
def _winslow_layout(n1: int, n2: int):
    """Where the 9 stencil weights of every interior point go: the banded matrix or the boundary's.

    Stencil order: centre, (i+1, j), (i-1, j), (i, j+1), (i, j-1), (i+1, j+1),
    (i-1, j-1), (i-1, j+1), (i+1, j-1); interior points numbered row by row, so the
    system has ``n2 - 1`` bands on either side of the diagonal. Returns, for the weights
    on interior neighbours, their indices in the flat (9, n1 - 2, n2 - 2) weights and
    flat positions in the LAPACK band storage; the same for boundary neighbours in the
    (interior x boundary) matrix; the interior and boundary point indices; the band width.
    """
    index = np.arange(n1 * n2).reshape(n1, n2)
    inside = np.zeros((n1, n2), dtype=bool)
    inside[1:-1, 1:-1] = True
    interior, boundary = index[inside], index[~inside]
    unknown = np.full(n1 * n2, -1)
    unknown[interior] = np.arange(len(interior))
    edge_column = np.full(n1 * n2, -1)
    edge_column[boundary] = np.arange(len(boundary))
    rows = np.arange(len(interior)).reshape(n1 - 2, n2 - 2)
    offsets = ((0, 0), (1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (-1, -1), (-1, 1), (1, -1))
    neighbour = np.stack([index[1 + di : n1 - 1 + di, 1 + dj : n2 - 1 + dj] for di, dj in offsets]).ravel()
    row = np.broadcast_to(rows, (9, n1 - 2, n2 - 2)).ravel()
    width = n2 - 1
    column = unknown[neighbour]
    on_band = column >= 0
    band_to = (2 * width + row[on_band] - column[on_band]) * len(interior) + column[on_band]
    edge_to = row[~on_band] * len(boundary) + edge_column[neighbour[~on_band]]
    return np.flatnonzero(on_band), band_to, np.flatnonzero(~on_band), edge_to, interior, boundary, width


def corner_jacobians(flat: np.ndarray, sign: float) -> np.ndarray:
    """Corner cross products (..., n1 - 1, n2 - 1, 4) of every cell of (..., n1, n2, k) grids, signed."""
    x, y = flat[..., 0], flat[..., 1]
    abx, aby = x[..., 1:, :-1] - x[..., :-1, :-1], y[..., 1:, :-1] - y[..., :-1, :-1]
    adx, ady = x[..., :-1, 1:] - x[..., :-1, :-1], y[..., :-1, 1:] - y[..., :-1, :-1]
    bcx, bcy = x[..., 1:, 1:] - x[..., 1:, :-1], y[..., 1:, 1:] - y[..., 1:, :-1]
    dcx, dcy = x[..., 1:, 1:] - x[..., :-1, 1:], y[..., 1:, 1:] - y[..., :-1, 1:]
    corners = [abx * ady - aby * adx, abx * bcy - aby * bcx, dcx * bcy - dcy * bcx, dcx * ady - dcy * adx]
    return sign * np.stack(corners, axis=-1)


#: Sweeps between fold and convergence checks of the Winslow iteration, and the largest
#: movement of a point in the last sweep (relative to the grid's extent) at which it has
#: converged: no later sweep would change the least folded state.
UNTANGLE_CHECK_EVERY = 5
UNTANGLE_TOLERANCE = 1e-5


def _winslow_sweeps(flat: np.ndarray) -> np.ndarray:
    """Winslow smoothing of a folded grid in its chart, boundary fixed (see fill_contour).

    The first two coordinates define the metric coefficients; every coordinate is updated
    with them. Gauss-Seidel over four colours (``(i % 2, j % 2)``: no two points of a colour
    share the 9-point stencil) with over-relaxation. Every ``UNTANGLE_CHECK_EVERY`` sweeps
    folds are counted and the iteration's progress checked: it stops at the first
    fold-free state, once converged (the last sweep moved no point by more than
    ``UNTANGLE_TOLERANCE`` times the grid's extent: coarse levels cannot resolve a narrow
    notch, so their folds never vanish, and sweeping on to the limit changed nothing), or
    at ``UNTANGLE_MAX_SWEEPS``, and returns the least folded state seen. If the folds grow,
    over-relaxation is dropped (it can excite an oscillation on badly folded grids).
    """
    grid = flat.transpose(2, 0, 1).copy()  # (k, n1, n2)
    n1, n2 = grid.shape[1:]
    extent = float(np.ptp(flat[..., :2].reshape(-1, 2), axis=0).max())
    best, best_folds = grid.copy(), folded_cells(flat)
    if best_folds == 0:
        return flat
    relaxation = UNTANGLE_RELAXATION
    colours = []
    for pi, pj in ((0, 0), (1, 1), (0, 1), (1, 0)):
        rows, columns = slice(1 + pi, n1 - 1, 2), slice(1 + pj, n2 - 1, 2)
        colours.append(
            (
                rows,
                columns,
                slice(2 + pi, n1, 2),
                slice(pi, n1 - 2, 2),
                slice(2 + pj, n2, 2),
                slice(pj, n2 - 2, 2),
            )
        )
    for sweep in range(1, UNTANGLE_MAX_SWEEPS + 1):
        check = sweep % UNTANGLE_CHECK_EVERY == 0
        moved = 0.0
        for rows, columns, east_rows, west_rows, north_columns, south_columns in colours:
            east, west = grid[:, east_rows, columns], grid[:, west_rows, columns]
            north, south = grid[:, rows, north_columns], grid[:, rows, south_columns]
            ux, uy = east[0] - west[0], east[1] - west[1]
            vx, vy = north[0] - south[0], north[1] - south[1]
            a = vx * vx + vy * vy
            b = ux * vx + uy * vy
            c = ux * ux + uy * uy
            twist = (
                grid[:, east_rows, north_columns]
                - grid[:, east_rows, south_columns]
                - grid[:, west_rows, north_columns]
                + grid[:, west_rows, south_columns]
            )
            # Central differences with unit spacing (the factors of 2 cancel in the ratio);
            # a + c = 0 only where all four neighbours coincide.
            scale = 2.0 * np.maximum(a + c, 1e-300)
            centre = grid[:, rows, columns]
            delta = relaxation * (
                (a * (east + west) + c * (north + south) - 0.5 * b * twist) / scale - centre
            )
            centre += delta
            if check and delta[0].size:  # a colour class is empty on grids with one interior line
                moved = max(moved, float(np.abs(delta[:2]).max()))
        if not check:
            continue
        folds = folded_cells(grid.transpose(1, 2, 0))
        if folds < best_folds:
            best, best_folds = grid.copy(), folds
        elif folds > best_folds:
            relaxation = 1.0
        if best_folds == 0 or moved <= UNTANGLE_TOLERANCE * extent:
            break
    return best.transpose(1, 2, 0).copy()


@lru_cache(maxsize=16)
def grid_triangles(count_u: int, count_v: int) -> np.ndarray:
    """Triangles of a ``count_u x count_v`` vertex grid (vertex ``i * count_v + j``), read-only.

    Wound counter-clockwise in (u, v), so each triangle's right-hand normal follows
    ``S_u x S_v``. Each quad a=(i, j), b=(i+1, j), c=(i+1, j+1), d=(i, j+1) is split along
    the diagonal through the nearest patch corner: the corner cells of a patch spanning a
    smooth contour have two nearly collinear boundary edges, and a triangle made of
    those three boundary points would be a sliver of either orientation.

    Returns
    -------
    (2 (count_u - 1) (count_v - 1), 3) int64 ndarray
    """
    i, j = np.meshgrid(np.arange(count_u - 1), np.arange(count_v - 1), indexing="ij")
    a = i * count_v + j
    b, c, d = a + count_v, a + count_v + 1, a + 1
    through_ac = ((i < (count_u - 1) / 2) == (j < (count_v - 1) / 2))[..., None]
    first = np.where(through_ac, np.stack([a, b, c], -1), np.stack([a, b, d], -1))
    second = np.where(through_ac, np.stack([a, c, d], -1), np.stack([b, c, d], -1))
    triangles = np.concatenate([first.reshape(-1, 3), second.reshape(-1, 3)]).astype(np.int64)
    triangles.setflags(write=False)
    return triangles


@lru_cache(maxsize=16)
def grid_tcoords(count_u: int, count_v: int) -> np.ndarray:
    """``(u, v)`` of every vertex of a uniform ``count_u x count_v`` grid: (n, 2), read-only."""
    u, v = np.meshgrid(np.linspace(0.0, 1.0, count_u), np.linspace(0.0, 1.0, count_v), indexing="ij")
    tcoords = np.stack([u.ravel(), v.ravel()], axis=1)
    tcoords.setflags(write=False)
    return tcoords


def grid_mesh(count_u: int, count_v: int) -> tuple[vtkPolyData, np.ndarray, np.ndarray]:
    """A new triangle mesh of a ``count_u x count_v`` grid, ready to receive its geometry.

    Triangles (:func:`grid_triangles`) and texture coordinates ("TCoords", ``(u, v)`` of
    :func:`grid_tcoords`) are copied from per-resolution templates; points and "Normals"
    are allocated, not initialised. The field data array "GridShape" holds
    ``(count_u, count_v)``.

    Returns
    -------
    polydata : vtkPolyData
    points : (count_u, count_v, 3) float64 ndarray
    normals : (count_u, count_v, 3) float32 ndarray
        Writeable views of the mesh's point and normal arrays (vertex ``i * count_v + j``).
    """
    cells_template, tcoords_template = _mesh_templates(count_u, count_v)
    polydata = vtkPolyData()
    vtk_points, points = _new_vtk_array(count_u * count_v, 3)
    polydata.SetPoints(vtkPoints())
    polydata.GetPoints().SetData(vtk_points)
    cells = vtkCellArray()
    cells.DeepCopy(cells_template)
    polydata.SetPolys(cells)
    vtk_normals, normals = _new_vtk_array(count_u * count_v, 3, "Normals", vtkFloatArray)
    polydata.GetPointData().SetNormals(vtk_normals)
    tcoords = vtkFloatArray()
    tcoords.DeepCopy(tcoords_template)
    polydata.GetPointData().SetTCoords(tcoords)
    grid_shape = vtkIntArray()
    grid_shape.SetName(GRID_SHAPE_ARRAY)
    grid_shape.InsertNextValue(count_u)
    grid_shape.InsertNextValue(count_v)
    polydata.GetFieldData().AddArray(grid_shape)
    shape = (count_u, count_v, 3)
    return polydata, points.reshape(shape), normals.reshape(shape)


def grid_mesh_views(polydata: vtkPolyData, count_u: int, count_v: int) -> tuple[np.ndarray, np.ndarray]:
    """Writeable views (count_u, count_v, 3) of the points and "Normals" of a mesh from :func:`grid_mesh`.

    The points are float64, the normals float32, as :func:`grid_mesh` makes them.

    Lets a displayed mesh be updated in place (no allocation) after an edit.

    Raises
    ------
    InputError
        If the mesh is not a ``count_u x count_v`` grid mesh made by :func:`grid_mesh`.
    """
    points = polydata.GetPoints() if isinstance(polydata, vtkPolyData) else None
    normals = polydata.GetPointData().GetNormals() if points is not None else None
    recorded = polydata.GetFieldData().GetArray(GRID_SHAPE_ARRAY) if points is not None else None
    count = count_u * count_v
    if (
        points is None
        or recorded is None
        or recorded.GetNumberOfTuples() != 2
        or (recorded.GetValue(0), recorded.GetValue(1)) != (count_u, count_v)
        or normals is None
        or points.GetNumberOfPoints() != count
        or polydata.GetNumberOfPolys() != 2 * (count_u - 1) * (count_v - 1)
        or points.GetData().GetDataType() != VTK_DOUBLE
        or normals.GetDataType() != VTK_FLOAT
        or normals.GetNumberOfComponents() != 3
    ):
        raise InputError(
            f"the mesh to update is not a {count_u} x {count_v} surface mesh made by mesh(): "
            "mesh with the same resolution first, or leave 'into' out"
        )
    shape = (count_u, count_v, 3)
    return (
        numpy_support.vtk_to_numpy(points.GetData()).reshape(shape),
        numpy_support.vtk_to_numpy(normals).reshape(shape),
    )


def grid_normals(points: np.ndarray, du: np.ndarray, dv: np.ndarray, *, out: np.ndarray) -> None:
    """Unit vertex normals ``S_u x S_v / |S_u x S_v|`` of a grid mesh, written into ``out``.

    Parameters
    ----------
    points : (R_u, R_v, 3) float ndarray
        Grid vertices.
    du, dv : (3, R_u, R_v) float ndarrays
        Partial derivatives at the vertices, coordinate axis first.
    out : (R_u, R_v, 3) float ndarray
        Receives the normals.

    Notes
    -----
    Where the analytic normal is undefined, or opposes the normal of the vertex's cell
    on the boundary ring, the cell's normal is used: at the corners of a patch spanning
    a smooth contour ``S_u`` and ``S_v`` are antiparallel, so there the analytic normal
    has no reliable direction (corners always take their cell's).
    """
    normals = np.empty(du.shape)
    normals[0] = du[1] * dv[2] - du[2] * dv[1]
    normals[1] = du[2] * dv[0] - du[0] * dv[2]
    normals[2] = du[0] * dv[1] - du[1] * dv[0]
    length = np.sqrt(np.einsum("kij,kij->ij", normals, normals))
    _repair_mesh_normals(points, normals, length)
    np.divide(normals, length, out=out.transpose(2, 0, 1))


def _repair_mesh_normals(points: np.ndarray, normals: np.ndarray, length: np.ndarray) -> None:
    """Replace undefined or cell-contradicting vertex normals (in place) by their cell's.

    ``points`` (R_u, R_v, 3); ``normals`` (3, R_u, R_v) not normalised; ``length`` their
    norms, updated with them. The cell of vertex (i, j) is (min(i, R_u - 2), min(j, R_v - 2));
    its normal is the cross product of its diagonals (the bilinear cell's normal at its
    centre). Checked: the boundary ring, where a patch spanning a smooth contour
    degenerates (its corners are always replaced), and vertices with a vanishing analytic
    normal; inside, S_u x S_v is the surface's own normal.
    """
    i, j, replace_always = _boundary_ring(*points.shape[:2])
    tiny = 1e-12 * max(float(length.max()), 1e-300)
    if length.min() <= tiny:
        degenerate_i, degenerate_j = np.nonzero(length <= tiny)
        i, j = np.concatenate([i, degenerate_i]), np.concatenate([j, degenerate_j])
        replace_always = np.concatenate([replace_always, np.ones(len(degenerate_i), dtype=bool)])
    ci, cj = np.minimum(i, points.shape[0] - 2), np.minimum(j, points.shape[1] - 2)
    cells = np.cross(points[ci + 1, cj + 1] - points[ci, cj], points[ci, cj + 1] - points[ci + 1, cj])
    bad = replace_always | (np.einsum("ki,ik->i", normals[:, i, j], cells) <= 0.0)
    normals[:, i[bad], j[bad]] = cells[bad].T
    length[i[bad], j[bad]] = np.linalg.norm(cells[bad], axis=1)


def _new_vtk_array(tuples: int, components: int, name: str | None = None, kind=vtkDoubleArray):
    """A new VTK array (float64 by default) and a writeable numpy view of its memory (n, components)."""
    array = kind()
    array.SetNumberOfComponents(components)
    array.SetNumberOfTuples(tuples)
    if name:
        array.SetName(name)
    return array, numpy_support.vtk_to_numpy(array)


@lru_cache(maxsize=16)
def _mesh_templates(count_u: int, count_v: int):
    """Triangle cells and (u, v) texture coordinates of a grid mesh; copied into each mesh.

    The cells use 32-bit storage and the texture coordinates float32: half the memory a
    new mesh has to fill (its cost is mostly first touches of fresh pages).
    """
    triangles = grid_triangles(count_u, count_v)
    if count_u * count_v >= 2**31:
        return polydata_from_arrays(np.zeros((count_u * count_v, 3)), triangles).GetPolys(), _tcoords(
            count_u, count_v
        )
    cells = vtkCellArray()
    offsets = np.arange(0, triangles.size + 1, 3, dtype=np.int32)
    cells.SetData(
        numpy_support.numpy_to_vtk(offsets, deep=True, array_type=VTK_TYPE_INT32),
        numpy_support.numpy_to_vtk(
            triangles.ravel().astype(np.int32), deep=True, array_type=VTK_TYPE_INT32
        ),
    )
    return cells, _tcoords(count_u, count_v)


def _tcoords(count_u: int, count_v: int) -> vtkFloatArray:
    tcoords = numpy_support.numpy_to_vtk(grid_tcoords(count_u, count_v).astype(np.float32), deep=True)
    tcoords.SetName("TCoords")
    return tcoords


@lru_cache(maxsize=16)
def _boundary_ring(count_u: int, count_v: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Indices (i, j) of the boundary vertices of a grid, and which of them are corners."""
    ring = np.zeros((count_u, count_v), dtype=bool)
    ring[[0, -1], :] = True
    ring[:, [0, -1]] = True
    i, j = np.nonzero(ring)
    corner = ((i == 0) | (i == count_u - 1)) & ((j == 0) | (j == count_v - 1))
    return i, j, corner
