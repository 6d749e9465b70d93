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
from .folds import corner_jacobians, folded_mask, orientation, repair_folds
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
#: are solved directly on the fine grid (step 3 of :func:`untangle`). With 4, the repair
#: could not undo the folds left on one of the 48 real contours of
#: benchmarks/bench_filling.py; with 6 every one ended fold-free.
WINDOW_MARGIN = 6
#: Over-relaxation factor of the fallback's Winslow sweeps (four-colour Gauss-Seidel;
#: larger factors excite oscillations on badly folded grids) and their limit.
UNTANGLE_RELAXATION = 1.5
UNTANGLE_MAX_SWEEPS = 100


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
       are repaired by moving their vertices (:func:`repair_folds`). If some remain, the
       earlier method runs too (Winslow sweeps over the whole fine grid from the
       transferred one, ``_winslow_sweeps``, then the repair with four pattern steps) and
       the less folded grid is returned: never more folds than that method leaves.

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
    if not folded.any():
        return flat
    solved = _solve_windows(flat, folded, sign)
    if folded_mask(solved, sign).any():
        solved = repair_folds(solved)
    folds = int(np.count_nonzero(folded_mask(solved, sign)))
    if folds:
        # Rare (none of the benchmark's 48 real fills): keep the better of this and the
        # earlier method, sweeps over the whole fine grid and a repair of four steps.
        swept = _winslow_sweeps(flat)
        if folded_mask(swept, sign).any():
            swept = repair_folds(swept, pattern_steps=4)
        if np.count_nonzero(folded_mask(swept, sign)) < folds:
            return swept
    return solved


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
