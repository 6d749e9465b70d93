"""Contour filling: a grid of points spanning a closed resection contour (METHOD.md section 3).

The closed contour (typically the EFA-smoothed, equidistant resampling of the spherical
cut) is split into four consecutive arcs, each interpolated by a cubic B-spline
(chord-length parameters, de Boor's knot averaging), and the interior is filled by
Coons' bilinearly blended transfinite interpolation of those four boundary curves.
On strongly non-convex contours (real liver cuts often have a deep notch) a Coons patch
folds over itself; such grids are untangled by elliptic (Winslow) smoothing with the
boundary held fixed. The grid feeds the tensor-product fit of :mod:`liverplan.stages.surface`::

    grid = fill_contour(contour, shape=(50, 50))
    surface = liverplan.stages.surface.fit_bezier(grid)     # uses grid.u, grid.v

Both steps work in a chart of the contour: its mean plane (coordinates x, y and the
height h above the plane; an affine frame, so Coons in the chart is Coons in 3D) or,
with ``conform=Sphere(...)``, the stereographic projection of the sphere, so the grid
maps back onto the sphere exactly.

Orientation: the grid boundary runs through the contour in its own order (u along the
first arc, v along the second), so the grid normal ``dG/du x dG/dv`` follows the
contour's direction by the right-hand rule. :meth:`liverplan.stages.surface.BezierSurface.orient_towards`
fixes the side later.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import BSpline, make_interp_spline

from ..errors import InputError
from ..kernels import grids
from ..kernels.bspline import averaging_knots, chord_length_params, int_pair, sample_interpolants
from ..kernels.geometry import as_points

__all__ = ["FilledGrid", "Sphere", "bspline_curve", "fill_contour", "MIN_CONTOUR_POINTS"]

#: Fewest distinct contour points accepted by :func:`fill_contour` (two per boundary arc
#: plus the shared corners, and fewer cannot describe a closed 3D curve usefully).
MIN_CONTOUR_POINTS = 8

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class Sphere:
    """A sphere to conform the filled grid to (the spherical cut of METHOD.md 1a).

    Attributes
    ----------
    center : tuple of 3 float
        Centre in millimetres (world frame), e.g. the external reference point P_E.
    radius : float
        Radius in millimetres, e.g. ``d_ref = |P_I - P_E|``.
    """

    center: tuple[float, float, float]
    radius: float

    def __post_init__(self):
        center = as_points(self.center, "Sphere center")
        if center.shape != (1, 3):
            raise InputError("Sphere center: expected one 3D point")
        radius = float(self.radius)
        if not np.isfinite(radius) or radius <= 0:
            raise InputError(f"Sphere radius must be a positive number of millimetres, got {self.radius!r}")
        object.__setattr__(self, "center", tuple(float(x) for x in center[0]))
        object.__setattr__(self, "radius", radius)

    def project(self, points: np.ndarray) -> np.ndarray:
        """Radial projection ``c + r (p - c) / |p - c|`` of (..., 3) points onto the sphere."""
        center = np.asarray(self.center)
        offsets = points - center
        distance = np.linalg.norm(offsets, axis=-1, keepdims=True)
        if np.any(distance < 1e-9 * self.radius):
            raise InputError(
                "a grid point lies at the sphere centre, so it cannot be projected onto the sphere: "
                "the contour does not bound a cap of this sphere (check conform=Sphere(...))"
            )
        return center + offsets * (self.radius / distance)


@dataclass(frozen=True, eq=False)
class FilledGrid:
    """Grid of points spanning a contour, with the parameters used to build it.

    ``numpy.asarray(grid)`` gives ``points``; :func:`liverplan.stages.surface.fit_bezier` and
    :func:`liverplan.stages.surface.fit_bspline` read ``u`` and ``v`` as the fitting parameters.

    Attributes
    ----------
    points : (n1, n2, 3) float64 ndarray, read-only
        Grid points in millimetres; ``points[i, j]`` is the point at ``(u[i], v[j])``.
        The four boundary rows/columns lie on the contour.
    u : (n1,) float64 ndarray, read-only
        Increasing parameters in [0, 1] along the first axis.
    v : (n2,) float64 ndarray, read-only
        Increasing parameters in [0, 1] along the second axis.
    corner_indices : tuple of 4 int
        Indices into the contour of the grid corners ``(0, 0), (1, 0), (1, 1), (0, 1)``.
    untangled : bool
        True when the Coons patch folded and was untangled by Winslow smoothing.
    folded_cells : int
        Cells that are not simple, positively oriented quadrilaterals in the contour's
        chart (fewer than three positive corner Jacobians); 0 means the grid has no fold
        and no self-intersection.
    """

    points: np.ndarray
    u: np.ndarray
    v: np.ndarray
    corner_indices: tuple[int, int, int, int] = (0, 0, 0, 0)
    untangled: bool = False
    folded_cells: int = 0

    def __post_init__(self):
        for name in ("points", "u", "v"):
            array = np.array(getattr(self, name), dtype=np.float64)
            array.setflags(write=False)
            object.__setattr__(self, name, array)
        if self.points.shape != (len(self.u), len(self.v), 3):
            raise InputError(
                f"FilledGrid: points of shape {self.points.shape} do not match "
                f"{len(self.u)} u and {len(self.v)} v parameters"
            )

    @property
    def shape(self) -> tuple[int, int]:
        """``(n1, n2)``."""
        return self.points.shape[:2]

    def boundary(self) -> np.ndarray:
        """The grid boundary as a closed ``(2 (n1 + n2) - 4, 3)`` polyline in contour order."""
        p = self.points
        return np.concatenate([p[:-1, 0], p[-1, :-1], p[:0:-1, -1], p[0, :0:-1]])

    def __array__(self, dtype=None, copy=None):
        return self.points if dtype is None else self.points.astype(dtype)


def bspline_curve(points, *, degree: int = 3, closed: bool = False) -> BSpline:
    """Interpolating B-spline through points (NURBS Book section 9.2.1).

    Open curves use chord-length parameters (eq. 9.5), a clamped knot vector from de
    Boor's averaging (eq. 9.8) and the banded collocation system solved by scipy.
    Closed curves are periodic splines through the points and back to the first, with
    chord-length parameters over the closed polygon and knots at those parameters
    (averaging needs clamped ends; for a periodic cubic, knots at the data parameters
    are the usual choice and also satisfy the Schoenberg-Whitney condition).

    Parameters
    ----------
    points : (n, 3) array_like of float
        Points to interpolate, in millimetres, in curve order. For ``closed=True`` do not
        repeat the first point at the end.
    degree : int
        Spline degree (default 3, cubic).
    closed : bool
        Periodic curve through the closing segment.

    Returns
    -------
    scipy.interpolate.BSpline
        ``curve(t)`` gives (len(t), 3) points for parameters t in [0, 1];
        ``curve(params) == points`` at the chord-length parameters of the points. A closed
        curve extrapolates periodically (``curve(t + 1) == curve(t)``).

    Raises
    ------
    InputError
        Non-finite points, fewer than ``degree + 1`` points, repeated consecutive points.
    """
    degree = int(degree)
    if degree < 1:
        raise InputError(f"bspline_curve: degree must be at least 1, got {degree}")
    points = as_points(points, "curve points", min_count=degree + 1)
    params = chord_length_params(points, closed=closed)
    if closed:
        if len(points) < degree + 2:
            raise InputError(f"bspline_curve: a closed curve of degree {degree} needs {degree + 2} points")
        closed_points = np.concatenate([points, points[:1]])
        return make_interp_spline(params, closed_points, k=degree, bc_type="periodic")
    knots = averaging_knots(params, degree)
    return make_interp_spline(params, points, k=degree, t=knots)


def fill_contour(contour_points, *, shape=(50, 50), conform: Sphere | None = None) -> FilledGrid:
    """Grid spanning a closed contour: four B-spline boundary arcs, Coons filling, untangling.

    1. Chart: the contour's mean plane (normal along its vector area, so the contour runs
       counter-clockwise in the chart), or the stereographic projection of ``conform``
       from the point opposite the contour's mean direction (contour points are first
       projected radially onto the sphere).
    2. Split the contour into four consecutive arcs at vertices chosen so that the arcs
       have (as nearly as the vertices allow) equal arc length. Among the quadruples (one
       per starting vertex) take the largest ``area * min_k sin(angle_k)`` of the corner
       quadrilateral in the chart (area from its diagonals, angle_k its corner angles);
       ties go to the first corner lowest in world (x, y, z). Near-rectangular patches,
       independent of where the contour starts.
    3. Interpolate each arc by a cubic B-spline (:func:`bspline_curve`; a lower degree
       when an arc has fewer than four points) and sample it at uniform parameters.
    4. Coons patch in the chart (Coons 1967; Farin, *Curves and Surfaces for CAGD*, ch. 22)::

           G(u, v) = (1 - v) c0(u) + v c1(u) + (1 - u) d0(v) + u d1(v)
                     - [(1-u)(1-v) P00 + u (1-v) P10 + (1-u) v P01 + u v P11]

       with c0 / c1 the arcs at v = 0 / 1 and d0 / d1 those at u = 0 / 1. In the plane
       chart every grid point is an affine combination of contour points: a planar
       contour gives a planar grid.
    5. If a cell folds in the chart (:func:`liverplan.kernels.grids.folded_cells`), solve
       Winslow's equations ``a x_uu - 2 b x_uv + c x_vv = 0`` with the boundary fixed
       (:func:`liverplan.kernels.grids.untangle`: Thompson, Warsi & Mastin, *Numerical Grid
       Generation*, 1985, ch. 6; solved directly on a coarse grid, transferred to the fine
       one by cubic splines, solved directly again in a window of the fine grid around
       each cluster of cells that still fold); the height above the
       plane follows the same equations, so it becomes harmonic over the planar domain.
       The continuous Winslow map never folds; cells still folded at a slit-like notch
       are repaired by local optimisation of their vertices. Any fold
       left is counted in ``folded_cells`` (and logged); untangling is skipped when the
       contour is not simple in its mean plane.
    6. Map back: plane chart to 3D, or stereographic chart onto the sphere (every grid
       point on it exactly; on a contour lying on the sphere the boundary stays on the
       contour).

    Parameters
    ----------
    contour_points : (m, 3) array_like of float
        Closed contour in millimetres, in order, first point not repeated (a repeated
        closing point is dropped), m >= 8 distinct points; typically the equidistant EFA
        resampling.
    shape : (int, int)
        Grid size ``(n1, n2)``, each at least 2.
    conform : Sphere, optional
        Sphere the grid lies on (the spherical cut's sphere).

    Returns
    -------
    FilledGrid
        ``points`` (n1, n2, 3), uniform parameters ``u`` (n1,), ``v`` (n2,) in [0, 1]
        (the boundary curves are sampled at those chord-length parameters), the contour
        indices of the corners, whether the grid was untangled and its folded cells.

    Raises
    ------
    InputError
        NaNs, fewer than 8 distinct points, a degenerate (collinear, or enclosing no area)
        contour, a bad shape, or a contour that does not bound a cap of the sphere.
    """
    points = _validate_contour(contour_points)
    n1, n2 = int_pair(shape, "shape", minimum=2)
    if conform is not None and not isinstance(conform, Sphere):
        raise InputError("conform must be a liverplan.stages.filling.Sphere(center, radius) or None")
    chart = _Chart.of_contour(points, conform)
    corners = _split_corners(points, chart.forward(points)[:, :2])
    arcs = [_arc(points, corners[k], corners[(k + 1) % 4]) for k in range(4)]
    # Boundary curves c0 (v = 0, corner 0 -> 1), d1 (u = 1, 1 -> 2), c1 (v = 1, 3 -> 2), d0 (u = 0, 0 -> 3).
    boundary_arcs = (arcs[0], arcs[2][::-1], arcs[3][::-1], arcs[1])
    # The final shape and the coarse one untangling starts from, sampled together: one
    # solve for the four curves, one projection and one chart transform for all samples.
    shapes = [(n1, n2), tuple(min(n, grids.WINSLOW_COARSE) for n in (n1, n2))]
    counts = sorted({n for grid_shape in shapes for n in grid_shape})
    if min(len(arc) for arc in boundary_arcs) > 3:
        per_curve = sample_interpolants(list(boundary_arcs), tuple(counts))
    else:  # an arc of three points or fewer: a lower degree for it (rare: 8 to 11 points)
        params = [np.linspace(0.0, 1.0, n) for n in counts]
        per_curve = [[curve(t) for t in params] for curve in map(_boundary_curve, boundary_arcs)]
    pieces = [per_curve[k][counts.index(grid_shape[k // 2])] for grid_shape in shapes for k in range(4)]
    joined = np.concatenate(pieces)
    if conform is not None:
        joined = conform.project(joined)
    ends = np.cumsum([len(piece) for piece in pieces])[:-1]
    split_3d, split_flat = np.split(joined, ends), np.split(chart.forward(joined), ends)
    sampled = {
        grid_shape: (split_3d[4 * k : 4 * k + 4], split_flat[4 * k : 4 * k + 4])
        for k, grid_shape in enumerate(shapes)
    }

    def boundary(grid_shape):
        """3D boundary samples (c0, c1, d0, d1) of a grid of that shape, and their chart coordinates."""
        return sampled[(int(grid_shape[0]), int(grid_shape[1]))]

    samples, flat_boundary = boundary((n1, n2))
    flat = grids.coons(*flat_boundary)
    folded = grids.folded_cells(flat)
    untangled = False
    if folded and grids.is_simple(grids.ring(flat[..., :2])):
        flat = grids.untangle(lambda grid_shape: boundary(grid_shape)[1], (n1, n2), start=flat)
        folded, untangled = grids.folded_cells(flat), True
    if folded:
        logger.warning(
            "the filled grid still has %d folded cells (of %d) near a sharp notch of the contour; "
            "a smoother contour (a lower EFA power) avoids it",
            folded,
            (n1 - 1) * (n2 - 1),
        )
    grid = chart.inverse(flat)
    # Exact boundary: the chart round trip reproduces it up to rounding.
    c0, c1, d0, d1 = samples
    grid[:, 0], grid[:, -1], grid[0, :], grid[-1, :] = c0, c1, d0, d1
    return FilledGrid(
        grid,
        np.linspace(0.0, 1.0, n1),
        np.linspace(0.0, 1.0, n2),
        tuple(int(c) for c in corners),
        untangled,
        int(folded),
    )


@dataclass(frozen=True)
class _Chart:
    """Plane chart ``p = origin + x e1 + y e2 + h normal``, or a stereographic chart of a sphere."""

    origin: np.ndarray
    e1: np.ndarray
    e2: np.ndarray
    normal: np.ndarray
    sphere: Sphere | None = None

    @classmethod
    def of_contour(cls, points: np.ndarray, sphere: Sphere | None) -> _Chart:
        if sphere is None:
            origin = points.mean(axis=0)
            centred = points - origin
            vector_area = 0.5 * np.cross(centred, np.roll(centred, -1, axis=0)).sum(axis=0)
            scale = np.ptp(points, axis=0).max()
            if np.linalg.norm(vector_area) <= 1e-9 * scale**2:
                raise InputError(
                    "contour: it encloses no area (a figure-eight or a curve retracing itself): "
                    "check the contour extraction"
                )
            axis = vector_area / np.linalg.norm(vector_area)
            first = np.linalg.svd(centred, full_matrices=False)[2][0]
        else:
            origin = np.asarray(sphere.center)
            directions = sphere.project(points) - origin
            mean_direction = directions.sum(axis=0)
            if np.linalg.norm(mean_direction) <= 1e-6 * len(points) * sphere.radius:
                raise InputError(
                    "the contour runs around the sphere (a great circle), so it bounds no definite cap: "
                    "use conform=None or move the reference points"
                )
            axis = mean_direction / np.linalg.norm(mean_direction)
            first = np.eye(3)[int(np.argmin(np.abs(axis)))]
        e1 = first - np.dot(first, axis) * axis
        e1 /= np.linalg.norm(e1)
        return cls(origin, e1, np.cross(axis, e1), axis, sphere)

    def forward(self, points: np.ndarray) -> np.ndarray:
        """Chart coordinates: (..., 3) (x, y, h) in the plane chart, (..., 2) (X, Y) on the sphere."""
        offsets = points - self.origin
        coords = np.stack([offsets @ self.e1, offsets @ self.e2, offsets @ self.normal], axis=-1)
        if self.sphere is None:
            return coords
        coords /= np.linalg.norm(offsets, axis=-1, keepdims=True)
        denominator = 1.0 + coords[..., 2:]
        if np.any(denominator <= 1e-9):
            raise InputError(
                "the contour does not bound a cap of the conform sphere: check conform=Sphere(...)"
            )
        return coords[..., :2] / denominator

    def inverse(self, coords: np.ndarray) -> np.ndarray:
        """3D points (..., 3) of chart coordinates."""
        x, y = coords[..., 0:1], coords[..., 1:2]
        if self.sphere is None:
            return self.origin + x * self.e1 + y * self.e2 + coords[..., 2:3] * self.normal
        rho2 = x * x + y * y
        unit = (2.0 * x * self.e1 + 2.0 * y * self.e2 + (1.0 - rho2) * self.normal) / (1.0 + rho2)
        return self.origin + self.sphere.radius * unit


def _validate_contour(contour_points) -> np.ndarray:
    points = as_points(contour_points, "contour", min_count=MIN_CONTOUR_POINTS)
    steps = np.linalg.norm(np.diff(points, axis=0, append=points[:1]), axis=1)
    scale = np.ptp(points, axis=0).max()
    if not scale > 0:
        raise InputError("contour: all points coincide; a closed contour around the resection is needed")
    # Consecutive duplicates (including a repeated closing point) would give zero-length
    # chords and a singular collocation system: keep one of each run.
    points = points[steps > 1e-9 * scale]
    if len(points) < MIN_CONTOUR_POINTS:
        raise InputError(
            f"contour: needs at least {MIN_CONTOUR_POINTS} distinct points, got {len(points)}; "
            "resample the contour more densely"
        )
    singular = np.linalg.svd(points - points.mean(axis=0), compute_uv=False)
    if singular[1] <= 1e-9 * singular[0]:
        raise InputError(
            "contour: the points are collinear, so they do not enclose an area to fill; "
            "check the contour extraction"
        )
    return points


def _split_corners(points: np.ndarray, flat: np.ndarray) -> np.ndarray:
    """Four corner indices: equal arc-length arcs, best-shaped corner quadrilateral.

    ``points`` are the 3D contour points (arc lengths), ``flat`` (m, 2) their chart
    coordinates (shape of the domain). Every start vertex gives one candidate.
    """
    count = len(points)
    steps = np.linalg.norm(np.diff(points, axis=0, append=points[:1]), axis=1)
    length = steps.sum()
    # Arc length at vertex k of the contour walked twice, so every start sees a full loop.
    s = np.concatenate([[0.0], np.cumsum(np.tile(steps, 2))])
    targets = s[:count, None] + length * np.arange(4) / 4.0
    after = np.clip(np.searchsorted(s, targets), 1, 2 * count)
    nearer_before = (targets - s[after - 1]) < (s[after] - targets)
    offsets = np.where(nearer_before, after - 1, after)
    offsets[:, 0] = np.arange(count)
    # Every arc needs two segments at least; fall back to equal vertex counts otherwise.
    bad = np.any(np.diff(np.concatenate([offsets, offsets[:, :1] + count], axis=1), axis=1) < 2, axis=1)
    offsets[bad] = np.arange(count)[bad, None] + (np.arange(4) * count) // 4
    offsets %= count
    corners = flat[offsets]
    area = 0.5 * np.abs(_cross2(corners[:, 2] - corners[:, 0], corners[:, 3] - corners[:, 1]))
    to_next = np.roll(corners, -1, axis=1) - corners
    to_previous = np.roll(corners, 1, axis=1) - corners
    sines = np.abs(_cross2(to_next, to_previous)) / (
        np.linalg.norm(to_next, axis=2) * np.linalg.norm(to_previous, axis=2)
    )
    # Area alone ties on every ellipse (all conjugate-diameter parallelograms have area
    # 2ab); the smallest corner sine prefers the near-rectangular split, whose corner
    # cells are the least skewed.
    score = area * sines.min(axis=1)
    # Rotations of one quadruple, and the starts of a symmetric contour, tie up to
    # rounding: the tie goes to the first corner lowest in world x, then y, then z, so
    # the choice does not depend on where the contour starts.
    tied = np.flatnonzero(score >= score.max() * (1.0 - 1e-9))
    first_corners = points[offsets[tied, 0]]
    best = tied[np.lexsort(first_corners.T[::-1])[0]]
    return offsets[best]


def _cross2(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _arc(points: np.ndarray, start: int, stop: int) -> np.ndarray:
    """Contour points from index start to index stop inclusive, walking forward cyclically."""
    if stop <= start:
        stop += len(points)
    return points[np.arange(start, stop + 1) % len(points)]


def _boundary_curve(arc: np.ndarray):
    """Interpolating B-spline of an arc whose end samples are exactly the arc's end points."""
    curve = bspline_curve(arc, degree=min(3, len(arc) - 1))

    def sample(params: np.ndarray) -> np.ndarray:
        samples = curve(params)
        # The interpolant passes through the end points up to rounding; make the corners
        # shared exactly by the two boundary curves that meet there.
        samples[0], samples[-1] = arc[0], arc[-1]
        return samples

    return sample
