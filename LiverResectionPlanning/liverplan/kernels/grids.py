"""Structured (u, v) grids: Coons patches, Winslow untangling, fold checks and repair.

Used by :mod:`liverplan.stages.filling` (the grid spanning a contour, METHOD.md section 3).
A grid is an array ``(n1, n2, k)``: point ``[i, j]`` sits at the uniform parameters
``(u_i, v_j)``; chart grids have k = 2 (or 3 with a height) coordinates. Triangle meshes
of grids live in :mod:`liverplan.kernels.gridmesh` (re-exported here).

References: S. A. Coons, *Surfaces for computer-aided design of space forms*, MIT 1967;
J. F. Thompson, Z. U. A. Warsi, C. W. Mastin, *Numerical Grid Generation*, 1985, ch. 6
(elliptic grid generation, Winslow's equations).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from scipy import ndimage
from scipy.linalg import get_lapack_funcs

from .bspline import interpolate_grid
from .gridmesh import (  # noqa: F401  (the mesh functions' earlier home: grids.grid_mesh still works)
    GRID_SHAPE_ARRAY,
    grid_mesh,
    grid_mesh_views,
    grid_normals,
    grid_tcoords,
    grid_triangles,
)

__all__ = [
    "coons",
    "ring",
    "signed_area",
    "folded_cells",
    "corner_jacobians",
    "is_simple",
    "untangle",
    "winslow_solve",
    "repair_folds",
    "grid_triangles",
    "grid_tcoords",
    "grid_mesh",
    "grid_mesh_views",
    "grid_normals",
]

#: Cells of margin around a cluster of folded cells in the window whose Winslow equations
#: are solved directly on the fine grid (step 3 of :func:`untangle`). On the 48 real
#: contours of benchmarks/bench_filling.py, 4 left folds the repair could not undo on one
#: of them; from 6 on every grid ended fold-free.
WINDOW_MARGIN = 6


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
    n1, n2 = len(c0), len(d0)
    u, v = np.linspace(0.0, 1.0, n1), np.linspace(0.0, 1.0, n2)
    # Per coordinate, a sum of six outer products: one (k, n1, 6) @ (k, 6, n2) product.
    left = np.empty((c0.shape[1], n1, 6))
    left[:, :, 0], left[:, :, 1] = c0.T, c1.T
    left[:, :, 2] = left[:, :, 4] = 1.0 - u
    left[:, :, 3] = left[:, :, 5] = u
    right = np.empty((c0.shape[1], 6, n2))
    right[:, 0], right[:, 1] = 1.0 - v, v
    right[:, 2], right[:, 3] = d0.T, d1.T
    p00, p10, p01, p11 = c0[0], c0[-1], c1[0], c1[-1]
    right[:, 4] = -(np.outer(p00, 1.0 - v) + np.outer(p01, v))
    right[:, 5] = -(np.outer(p10, 1.0 - v) + np.outer(p11, v))
    grid = np.matmul(left, right).transpose(1, 2, 0).copy()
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
    return int(np.count_nonzero(folded_mask(flat, orientation(flat))))


def orientation(flat: np.ndarray) -> float:
    """+1.0 when the boundary of the grid (n1, n2, k >= 2) runs counter-clockwise, else -1.0."""
    x, y = ring(flat[..., :2]).T
    return 1.0 if np.dot(x, np.roll(y, -1)) >= np.dot(np.roll(x, -1), y) else -1.0


def folded_mask(flat: np.ndarray, sign: float) -> np.ndarray:
    """(n1 - 1, n2 - 1) bool: the folded cells (see :func:`folded_cells`) of a grid of that orientation.

    The corners of :func:`corner_jacobians`; the edges along u and along v are each one
    difference of the grid, shared by the cells on either side.
    """
    x, y = flat[..., 0], flat[..., 1]
    if sign < 0:
        x, y = y, x  # swapping the coordinates reverses every cross product
    ux, uy = x[1:] - x[:-1], y[1:] - y[:-1]  # (n1 - 1, n2): ab, and dc one column on
    vx, vy = x[:, 1:] - x[:, :-1], y[:, 1:] - y[:, :-1]  # (n1, n2 - 1): ad, and bc one row on
    abx, aby, dcx, dcy = ux[:, :-1], uy[:, :-1], ux[:, 1:], uy[:, 1:]
    adx, ady, bcx, bcy = vx[:-1], vy[:-1], vx[1:], vy[1:]
    positive = (abx * ady > aby * adx).view(np.int8)
    positive += abx * bcy > aby * bcx
    positive += dcx * bcy > dcy * bcx
    positive += dcx * ady > dcy * adx
    return positive < 3


def is_simple(polygon: np.ndarray) -> bool:
    """True when no two non-adjacent edges of the closed 2D polygon intersect.

    Only pairs of edges whose bounding boxes overlap are tested exactly (orientation
    signs). The pairs come from a sweep along x: with the edges sorted by the low end of
    their x range, edge a overlaps in x exactly the later edges whose low end is at most
    its high end, a contiguous run of the sorted order (closed boxes: touching edges are
    tested too).
    """
    start = polygon[:, :2]
    end = np.roll(start, -1, axis=0)
    low, high = np.minimum(start, end), np.maximum(start, end)
    count = len(polygon)
    order = np.argsort(low[:, 0], kind="stable")
    sorted_low = low[order, 0]
    stop = np.searchsorted(sorted_low, high[order, 0], side="right")
    runs = np.maximum(stop - np.arange(1, count + 1), 0)
    first = np.repeat(np.arange(count), runs)
    second = first + 1 + np.arange(int(runs.sum())) - np.repeat(np.cumsum(runs) - runs, runs)
    i, j = order[first], order[second]
    gap = np.abs(i - j)
    keep = (gap > 1) & (gap < count - 1)  # neighbours share an end point
    keep &= (low[i, 1] <= high[j, 1]) & (low[j, 1] <= high[i, 1])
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
    3. Where cells still fold (a notch narrower than the coarse cells), the equations are
       solved directly on the fine grid in a window around each cluster of folded cells
       (``WINDOW_MARGIN`` cells wider on every side, its edges held), until no cell of
       the window folds or the iteration converges.
    4. Cells still folded at a slit-like notch, where even the discrete equations fold,
       are repaired by moving their vertices (:func:`repair_folds`).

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
        and so become harmonic functions over the planar domain (the repair moves the
        first two only).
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
    sign = orientation(flat)
    folded = folded_mask(flat, sign)
    if folded.any():
        flat = _solve_windows(flat, folded, sign)
        if folded_mask(flat, sign).any():
            flat = repair_folds(flat)
    return flat


def _solve_windows(flat: np.ndarray, folded: np.ndarray, sign: float) -> np.ndarray:
    """The grid with the Winslow equations solved in a window around each cluster of folded cells."""
    flat = flat.copy()
    grown = ndimage.binary_dilation(folded, structure=np.ones((3, 3), dtype=bool), iterations=WINDOW_MARGIN)
    labels, _ = ndimage.label(grown)
    for rows, columns in ndimage.find_objects(labels):
        # Cells (i, j) to vertices (i .. i + 1, j .. j + 1); the window's edges stay.
        window = (slice(rows.start, rows.stop + 1), slice(columns.start, columns.stop + 1))
        part = flat[window]
        # Points are numbered row by row: the band of the system is as wide as a row.
        swap = part.shape[1] > part.shape[0]
        # Transposed, the window runs the other way round.
        solved = winslow_solve(
            part.transpose(1, 0, 2) if swap else part, until_unfolded=-sign if swap else sign
        )
        flat[window] = solved.transpose(1, 0, 2) if swap else solved
    return flat


#: Largest coarse grid side on which the Winslow equations are solved directly, the
#: relative movement at which the Picard iteration has converged, and its step limit.
WINSLOW_COARSE = 13
WINSLOW_TOLERANCE = 1e-4
WINSLOW_MAX_STEPS = 40


def winslow_solve(
    flat: np.ndarray, *, tolerance: float = WINSLOW_TOLERANCE, until_unfolded: float | None = None
) -> np.ndarray:
    """The discrete Winslow grid with the boundary of ``flat`` (n1, n2, k), by Picard iteration.

    Each step freezes the coefficients ``a, b, c`` (central differences, normalised by
    ``a + c``) at the current grid and solves the linear 9-point system of all interior
    points at once (one banded LU, every coordinate a right-hand side), until no point
    moves by more than ``tolerance`` times the grid's extent (or ``WINSLOW_MAX_STEPS``).
    Meant for grids of up to about a thousand points (the band is ``n2 - 1`` wide): the
    system's layout is cached per shape.

    ``until_unfolded``: the orientation (+1 / -1) of a window of a larger grid; the
    iteration then also stops at the first step after which no cell of it folds, or
    when two steps have not reduced its folded cells.
    """
    n1, n2, k = flat.shape
    if n1 < 3 or n2 < 3:
        return flat.copy()
    layout = _winslow_layout(n1, n2)
    band_from, band_to, edge_from, edge_to, interior, boundary, width = layout
    grid = flat.reshape(n1 * n2, k).copy()
    g = grid.reshape(n1, n2, k)
    extent = float(np.ptp(flat[..., :2].reshape(-1, 2), axis=0).max())
    limit = tolerance * extent
    held = grid[boundary]  # the boundary never moves
    values = np.empty((9, n1 - 2, n2 - 2))
    values[0] = -2.0
    flat_values = values.reshape(-1)
    # LAPACK band storage with ``width`` extra rows on top for the LU's fill-in.
    band = np.zeros((3 * width + 1, len(interior)))
    band_flat = band.reshape(-1)
    (gbsv,) = get_lapack_funcs(("gbsv",), (band,))
    edge = np.zeros((len(interior), len(boundary)))
    edge_flat = edge.reshape(-1)
    folds = []
    for _ in range(WINSLOW_MAX_STEPS):
        u = g[2:, 1:-1, :2] - g[:-2, 1:-1, :2]
        v = g[1:-1, 2:, :2] - g[1:-1, :-2, :2]
        a = np.einsum("ijk,ijk->ij", v, v)
        c = np.einsum("ijk,ijk->ij", u, u)
        inverse = 1.0 / np.maximum(a + c, 1e-300)
        np.multiply(a, inverse, out=values[1])
        values[2] = values[1]
        np.multiply(c, inverse, out=values[3])
        values[4] = values[3]
        np.multiply(np.einsum("ijk,ijk->ij", u, v), -0.5 * inverse, out=values[5])
        values[6] = values[5]
        np.negative(values[5], out=values[7])
        values[8] = values[7]
        band_flat[band_to] = flat_values[band_from]
        edge_flat[edge_to] = flat_values[edge_from]
        _, _, solution, info = gbsv(width, width, band, edge @ held, overwrite_b=True)
        if info != 0:  # a singular frozen system (all points of a stencil coincide)
            break
        solution = -solution  # the system is A x = -E b
        moved = float(np.abs(solution[:, :2] - grid[interior, :2]).max())
        grid[interior] = solution
        if moved <= limit:
            break
        if until_unfolded is not None:
            folds.append(int(np.count_nonzero(folded_mask(g, until_unfolded))))
            # Fold-free, or no fewer folds in two steps: a fold the discrete equations
            # keep (a slit-like notch) is for the repair, converged or not.
            if folds[-1] == 0 or (len(folds) > 2 and folds[-1] >= folds[-3]):
                break
    return grid.reshape(n1, n2, k)


@lru_cache(maxsize=64)  # windows of the fine grid come in many shapes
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


#: Rounds of the fold repair, and pattern-search steps per colour and round.
REPAIR_ROUNDS = 18
PATTERN_STEPS = 1
#: The repair's candidate moves of a vertex: 8 directions on rings of shrinking radius,
#: in units of the local grid step.
_PATTERN = (
    np.array([1.2, 0.6, 0.3, 0.15, 0.075, 0.03, 0.01])[:, None, None]
    * np.stack([np.cos(np.arange(8) * np.pi / 4), np.sin(np.arange(8) * np.pi / 4)], axis=1)[None]
).reshape(-1, 2)


def repair_folds(flat: np.ndarray, rounds: int = REPAIR_ROUNDS) -> np.ndarray:
    """Move the interior vertices of folded cells until no cell folds (vectorised search).

    Local optimisation-based untangling (Freitag & Plassmann, Int. J. Numer. Meth. Eng.
    2000): each vertex is placed where the worst of its four cells is best, measured by
    the cell's second-smallest corner Jacobian (positive exactly when the cell is simple
    and oriented, see :func:`folded_cells`). The vertices of folded cells (and, in the
    second and third of every three rounds, one or two rings of their neighbours: a fold
    squeezed between fixed vertices needs room made around it) are moved together, one
    of four colours ``(i % 2, j % 2)`` at a time (two vertices of a colour share no cell,
    so their moves are independent), each to the best of a pattern of candidate positions
    around it: the mean of its four neighbours and points on rings of shrinking radius.
    Moves are only kept when they improve; the least folded state is returned; the
    boundary and further coordinates (a height) stay.
    """
    flat = flat.copy()
    sign = orientation(flat)
    n1, n2 = flat.shape[:2]
    best, best_folds = flat.copy(), n1 * n2
    offsets = np.arange(-1, 2)
    for round_index in range(rounds):
        folded = folded_mask(flat, sign)
        folds = int(np.count_nonzero(folded))
        if folds < best_folds:
            best, best_folds = flat.copy(), folds
        if not folds:
            break
        touched = _dilate_cells(folded, 1 + round_index % 3)
        touched[[0, -1], :] = False
        touched[:, [0, -1]] = False  # boundary vertices stay on the contour
        for pi, pj in ((0, 0), (1, 1), (0, 1), (1, 0)):
            i, j = np.nonzero(touched[pi::2, pj::2])
            if len(i) == 0:
                continue
            i, j = 2 * i + pi, 2 * j + pj
            rows = i[:, None, None] + offsets[None, :, None]
            columns = j[:, None, None] + offsets[None, None, :]
            flat[i, j, :2] = _best_positions(flat[rows, columns, :2], sign)
    if folded_cells(flat) < best_folds:
        return flat
    return best


def _best_positions(patch: np.ndarray, sign: float) -> np.ndarray:
    """New centres of 3 x 3 vertex patches (m, 3, 3, 2) after ``PATTERN_STEPS`` pattern-search steps.

    Candidates of a step: the current centre, the mean of its four neighbours, and the
    centre plus ``_PATTERN`` scaled by the local step. The score of a position is the
    smallest, over the four cells around the centre, of the cell's second-smallest corner
    Jacobian; the current centre wins ties, so a vertex only moves when its worst cell
    improves. Every corner Jacobian is the cross product of two cell edges, affine in the
    centre (where both edges end at it, its cross product with itself vanishes), so the
    Jacobians are evaluated at the centre and for unit moves along x and y only, and
    every candidate costs one small matrix product.
    """
    centre = patch[:, 1, 1].copy()
    step = 0.5 * (
        np.linalg.norm(patch[:, 2, 1] - patch[:, 0, 1], axis=1)
        + np.linalg.norm(patch[:, 1, 2] - patch[:, 1, 0], axis=1)
    )
    neighbours = 0.25 * (patch[:, 0, 1] + patch[:, 2, 1] + patch[:, 1, 0] + patch[:, 1, 2])
    moved = np.broadcast_to(patch[:, None], (len(patch), 3, 3, 3, 2)).copy()
    moved[:, 1, 1, 1, 0] += 1.0
    moved[:, 2, 1, 1, 1] += 1.0
    jacobians = corner_jacobians(moved, sign).reshape(len(patch), 3, 16)
    at_centre = jacobians[:, 0]  # (m, 16): 4 cells x 4 corners
    slopes = jacobians[:, 1:] - at_centre[:, None]  # (m, 2, 16): change per unit move in x, y
    pattern = step[:, None, None] * _PATTERN[None]  # (m, C, 2)
    start = patch[:, 1, 1]
    for _ in range(PATTERN_STEPS):
        candidates = np.concatenate([centre[:, None], neighbours[:, None], centre[:, None] + pattern], axis=1)
        shift = candidates - start[:, None]
        values = (
            at_centre[:, None] + shift[..., :1] * slopes[:, None, 0] + shift[..., 1:] * slopes[:, None, 1]
        )
        score = _second_smallest(values.reshape(values.shape[:2] + (4, 4))).min(axis=-1)  # (m, C + 2)
        best = np.argmax(score, axis=1)  # the first maximum: the current centre on ties
        centre = candidates[np.arange(len(patch)), best]
    return centre


def _second_smallest(values: np.ndarray) -> np.ndarray:
    """The second-smallest of the 4 values along the last axis (a sorting network, no sort)."""
    a, b, c, d = values[..., 0], values[..., 1], values[..., 2], values[..., 3]
    low_ab, low_cd = np.minimum(a, b), np.minimum(c, d)
    return np.minimum(np.maximum(low_ab, low_cd), np.minimum(np.maximum(a, b), np.maximum(c, d)))


def _dilate_cells(cells: np.ndarray, grow: int) -> np.ndarray:
    """Vertices (n1, n2) within ``grow - 1`` vertex rings of the given cells (n1 - 1, n2 - 1)."""
    n1, n2 = cells.shape[0] + 1, cells.shape[1] + 1
    vertices = np.zeros((n1, n2), dtype=bool)
    for a in (0, 1):
        for b in (0, 1):
            vertices[a : n1 - 1 + a, b : n2 - 1 + b] |= cells
    for _ in range(grow - 1):
        grown = vertices.copy()
        grown[1:] |= vertices[:-1]
        grown[:-1] |= vertices[1:]
        grown[:, 1:] |= vertices[:, :-1]
        grown[:, :-1] |= vertices[:, 1:]
        vertices = grown
    return vertices
