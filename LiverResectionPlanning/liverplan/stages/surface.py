"""Resection surfaces: tensor-product Bezier, B-spline and NURBS patches (METHOD.md section 4).

A surface is fitted once to the filled grid (least squares) and then edited by moving its
control points; an edit re-evaluates the surface and never re-fits it::

    surface = fit_bezier(grid, degree=(3, 3)).orient_towards(tumour_centre)
    mesh = surface.mesh(resolution=(200, 200))          # triangles, normals, (u, v)
    edited = surface.with_control_point(1, 2, new_position)

Sign convention (used by volumetry and margins): the normal is
``n = S_u x S_v / |S_u x S_v|``. After :meth:`orient_towards` with a point on the tumour
side, normals point from the resected (tumour) side towards the remnant, i.e. away from
that point. Mesh triangles are wound so that their right-hand normal agrees with ``n``.

Evaluation is separable: with basis matrices ``Bu`` (len(u), n_u) and ``Bv`` (len(v), n_v)
a grid of points is ``Bu @ C @ Bv.T`` per coordinate (rational surfaces use homogeneous
coordinates ``(w P, w)``). Bernstein and B-spline bases: :mod:`liverplan.kernels.bspline`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import lru_cache

import numpy as np
from vtkmodules.vtkCommonDataModel import vtkPolyData

from ..errors import InputError
from ..kernels.bspline import (
    approximation_knots,
    basis_matrix,
    bernstein_fit_basis,
    bernstein_matrix,
    bezier_knots,
    evaluation_params,
    full_rank_lstsq,
    grid_and_params,
    int_pair,
    separable_lstsq,
    single_threaded_blas,
    validate_knots,
)
from ..kernels.geometry import as_points
from ..kernels.gridmesh import grid_mesh, grid_mesh_views, grid_normals, polynomial_mesh

__all__ = [
    "BezierSurface",
    "BSplineSurface",
    "fit_bezier",
    "fit_bspline",
    "surface_from_dict",
]

#: Samples per direction used by :meth:`orient_towards` to find the side of a point.
_ORIENT_SAMPLES = 33


class _TensorProductSurface:
    """Evaluation, meshing and editing shared by the Bezier and B-spline/NURBS surfaces.

    Subclasses are frozen dataclasses with ``control_points`` (n_u, n_v, 3) and provide
    ``_basis(axis, params, derivative)``, ``degree`` and ``weights`` (None or (n_u, n_v)).
    """

    control_points: np.ndarray
    weights: np.ndarray | None
    fit_rms_mm: float | None
    fit_max_mm: float | None

    @property
    def rational(self) -> bool:
        """True for a NURBS surface (weights given)."""
        return self.weights is not None

    def _coefficients(self) -> np.ndarray:
        """Control points, homogeneous ``(w P, w)`` when rational, component axis first."""
        if self.weights is None:
            return self.control_points.transpose(2, 0, 1)
        weighted = np.concatenate(
            [self.control_points * self.weights[..., None], self.weights[..., None]], axis=-1
        )
        return weighted.transpose(2, 0, 1)

    def _components(self, bu, bv, du=None, dv=None, *, grid: bool, points_out=None) -> list[np.ndarray]:
        """``[S]`` or ``[S, S_u, S_v]`` with the coordinate axis first: (3, a, b) or (3, n).

        ``bu``, ``bv`` are basis matrices at the u and v parameters, ``du``, ``dv`` their
        derivatives (None: points only). Component-major layout keeps every product a
        contiguous matrix product (the mesh path depends on it for speed). ``points_out``:
        a (3, a, b) array view receiving the points of a polynomial grid evaluation.
        """
        coefficients = self._coefficients()  # (c, n_u, n_v)
        if grid:
            along_u = bu @ coefficients  # (c, a, n_v)
            into = points_out if self.weights is None else None
            values = [np.matmul(along_u, bv.T, out=into)]
            if du is not None:
                values += [(du @ coefficients) @ bv.T, along_u @ dv.T]
        else:
            values = [np.einsum("ni,cij,nj->cn", bu, coefficients, bv, optimize=True)]
            if du is not None:
                values.append(np.einsum("ni,cij,nj->cn", du, coefficients, bv, optimize=True))
                values.append(np.einsum("ni,cij,nj->cn", bu, coefficients, dv, optimize=True))
        if self.weights is not None:
            # Quotient rule on homogeneous coordinates (NURBS Book eq. 4.20 for surfaces).
            weight = values[0][3]
            point = values[0][:3] / weight
            values = [point] + [(d[:3] - d[3] * point) / weight for d in values[1:]]
            if points_out is not None and grid:
                points_out[...] = point
        return values

    def _evaluate(self, u, v, *, grid: bool, derivatives: bool) -> list[np.ndarray]:
        """Points (and first partial derivatives) at (u, v), each of shape (..., 3)."""
        u, v, shape = evaluation_params(u, v, grid=grid)
        bases = [self._basis(0, u, 0), self._basis(1, v, 0)]
        if derivatives:
            bases += [self._basis(0, u, 1), self._basis(1, v, 1)]
        values = self._components(*bases, grid=grid)
        return [np.ascontiguousarray(np.moveaxis(value, 0, -1)).reshape(shape + (3,)) for value in values]

    def _uniform_basis(self, axis: int, count: int, derivative: int) -> np.ndarray:
        """Basis matrix at ``count`` uniform parameters, cached (meshes re-use it after edits)."""
        knots = None if isinstance(self, BezierSurface) else tuple(self.knots[axis])
        return _cached_uniform_basis(self.degree[axis], knots, count, derivative)

    def evaluate(self, u, v, *, grid: bool = False) -> np.ndarray:
        """Surface points ``S(u, v)`` in millimetres.

        Parameters
        ----------
        u, v : float or array_like of float in [0, 1]
            Parameters. Pointwise (default): broadcast together, the result has their
            shape plus a trailing 3. ``grid=True``: 1-D arrays, result (len(u), len(v), 3).
        grid : bool
            Evaluate on the tensor grid ``u x v`` (separable, fastest).

        Returns
        -------
        (..., 3) float64 ndarray
        """
        return self._evaluate(u, v, grid=grid, derivatives=False)[0]

    def derivatives(self, u, v, *, grid: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """First partial derivatives ``(S_u, S_v)`` (millimetres per unit parameter).

        Same parameters and shapes as :meth:`evaluate`.
        """
        _, du, dv = self._evaluate(u, v, grid=grid, derivatives=True)
        return du, dv

    def normals(self, u, v, *, grid: bool = False) -> np.ndarray:
        """Unit normals ``S_u x S_v / |S_u x S_v|`` (see the module's sign convention).

        Where the normal is undefined (``S_u x S_v = 0``, e.g. at a collapsed edge) it is
        taken slightly inside the parameter square, towards (0.5, 0.5); it is NaN only
        where the surface has no tangent plane even there (a net collapsed to a curve).
        """
        u_in, v_in, shape = evaluation_params(u, v, grid=grid)
        _, du, dv = self._evaluate(u_in, v_in, grid=grid, derivatives=True)
        cross = np.cross(du, dv)
        norm = np.linalg.norm(cross, axis=-1)
        length_u, length_v = np.linalg.norm(du, axis=-1), np.linalg.norm(dv, axis=-1)
        # A derivative at rounding level (a collapsed edge) gives a cross product of noise.
        size = max(float(np.ptp(self.control_points.reshape(-1, 3), axis=0).max()), 1e-300)
        bad = (length_u <= 1e-9 * size) | (length_v <= 1e-9 * size) | (norm <= 1e-12 * length_u * length_v)
        if np.any(bad):
            uu, vv = np.meshgrid(u_in, v_in, indexing="ij") if grid else (u_in, v_in)
            uu, vv = uu.reshape(bad.shape)[bad], vv.reshape(bad.shape)[bad]
            nudge = 1e-6
            _, du2, dv2 = self._evaluate(
                uu + (0.5 - uu) * nudge, vv + (0.5 - vv) * nudge, grid=False, derivatives=True
            )
            cross[bad] = np.cross(du2, dv2)
            norm[bad] = np.linalg.norm(cross[bad], axis=-1)
        with np.errstate(invalid="ignore", divide="ignore"):
            return (cross / norm[..., None]).reshape(shape + (3,))

    def mesh(self, resolution=(200, 200), *, into: vtkPolyData | None = None) -> vtkPolyData:
        """Triangulated sampling of the surface for display, volumetry and margins.

        Parameters
        ----------
        resolution : (int, int)
            Samples ``(R_u, R_v)`` at uniform parameters, each at least 2.
        into : vtkPolyData, optional
            A mesh made by ``mesh`` at the same resolution (of this or another surface) to
            update in place: its points and normals are overwritten and marked modified,
            nothing is allocated. This is the fast path for interactive edits of a
            displayed surface.

        Returns
        -------
        vtkPolyData
            ``R_u * R_v`` points (index ``i * R_v + j`` at ``(u_i, v_j)``), ``2 (R_u - 1)
            (R_v - 1)`` triangles wound along the normal, point normals ("Normals", unit,
            float32, module sign convention) and texture coordinates ("TCoords", ``(u, v)``,
            float32). At the
            patch corners, where a patch spanning a smooth contour has ``S_u`` and ``S_v``
            antiparallel, and wherever the analytic normal is undefined or opposes its
            cell, the vertex takes the normal of its cell. Field data "GridShape" holds
            ``(R_u, R_v)``. ``into`` when given.
        """
        count_u, count_v = int_pair(resolution, "resolution", minimum=2)
        bases = [self._uniform_basis(0, count_u, 0), self._uniform_basis(1, count_v, 0)]
        bases += [self._uniform_basis(0, count_u, 1), self._uniform_basis(1, count_v, 1)]
        # Points and normals are written straight into the mesh's VTK arrays (no copies).
        if into is None:
            polydata, points, normals = grid_mesh(count_u, count_v)
        else:
            polydata, (points, normals) = into, grid_mesh_views(into, count_u, count_v)
        if self.weights is None:
            polynomial_mesh(
                self.control_points, bases, points, normals, bezier=isinstance(self, BezierSurface)
            )
        else:
            _, du, dv = self._components(*bases, grid=True, points_out=points.transpose(2, 0, 1))
            grid_normals(points, du, dv, out=normals)
        if into is not None:
            polydata.GetPoints().Modified()
            polydata.GetPointData().GetNormals().Modified()
            polydata.Modified()
        return polydata

    def with_control_point(self, i: int, j: int, position):
        """A new surface with control point ``(i, j)`` moved to ``position`` (the surgeon's edit).

        The fit statistics of the result are None: it is no longer the least-squares fit.
        """
        n_u, n_v = self.control_points.shape[:2]
        if not (isinstance(i, (int, np.integer)) and isinstance(j, (int, np.integer))):
            raise InputError(f"control point indices must be integers, got ({i!r}, {j!r})")
        if not (0 <= i < n_u and 0 <= j < n_v):
            raise InputError(f"control point ({i}, {j}) does not exist: the net has {n_u} x {n_v} points")
        position = as_points(position, "control point position")
        if position.shape != (1, 3):
            raise InputError("control point position: expected one 3D point")
        control_points = self.control_points.copy()
        control_points[i, j] = position[0]
        return replace(self, control_points=control_points, fit_rms_mm=None, fit_max_mm=None)

    def orient_towards(self, point):
        """This surface, or its u-reversed copy, with normals pointing away from ``point``.

        ``point`` is on the resected (tumour) side, e.g. the tumour centre; the result's
        normals point from that side towards the remnant. The side is that of the surface
        cell nearest to the point (a 33 x 33 sampling): the sign of ``n . (S - point)``.
        Reversing u (control rows in reverse order, knots mirrored) flips every normal and
        leaves the surface's shape unchanged.

        Raises
        ------
        InputError
            If the point lies on the surface (no side).
        """
        point = as_points(point, "orientation point")
        if point.shape != (1, 3):
            raise InputError("orientation point: expected one 3D point")
        t = np.linspace(0.0, 1.0, _ORIENT_SAMPLES)
        samples = self.evaluate(t, t, grid=True)
        centres = 0.25 * (samples[1:, 1:] + samples[:-1, :-1] + samples[1:, :-1] + samples[:-1, 1:])
        cells = np.cross(samples[1:, 1:] - samples[:-1, :-1], samples[:-1, 1:] - samples[1:, :-1])
        offsets = (centres - point[0]).reshape(-1, 3)
        nearest = int(np.argmin(np.einsum("ij,ij->i", offsets, offsets)))
        side = float(np.dot(cells.reshape(-1, 3)[nearest], offsets[nearest]))
        size = float(np.ptp(samples.reshape(-1, 3), axis=0).max())
        if abs(side) <= 1e-9 * size**3 or np.linalg.norm(offsets[nearest]) <= 1e-9 * size:
            raise InputError(
                "the orientation point lies on the resection surface, so it has no side: "
                "give a point inside the tumour"
            )
        return self if side > 0 else self._reversed_u()

    def to_dict(self) -> dict:
        """JSON-friendly description (lists of floats) for plan files; see :func:`surface_from_dict`.

        Keys: ``type`` ("bezier", "bspline" or "nurbs"), ``degree`` [p, q],
        ``control_points`` (n_u, n_v, 3) nested lists in millimetres, ``knots``
        [knots_u, knots_v] (clamped on [0, 1]; a Bezier's are p + 1 zeros and ones),
        ``weights`` (n_u, n_v) nested lists or None, ``fit_rms_mm``, ``fit_max_mm``.
        """
        return {
            "type": self._type_name(),
            "degree": [int(d) for d in self.degree],
            "control_points": self.control_points.tolist(),
            "knots": [k.tolist() for k in self.knots],
            "weights": None if self.weights is None else self.weights.tolist(),
            "fit_rms_mm": self.fit_rms_mm,
            "fit_max_mm": self.fit_max_mm,
        }

    @classmethod
    def from_dict(cls, data: dict):
        """Inverse of :meth:`to_dict`; the description's type must match the class."""
        surface = surface_from_dict(data)
        if not isinstance(surface, cls):
            raise InputError(f"a {cls.__name__} cannot be read from a surface of type {data.get('type')!r}")
        return surface


def _read_only(array) -> np.ndarray:
    array = np.array(array, dtype=np.float64)
    array.setflags(write=False)
    return array


def _validated_control_points(control_points) -> np.ndarray:
    try:
        array = np.array(control_points, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"control points: expected an (n_u, n_v, 3) array of numbers ({exc})") from None
    if array.ndim != 3 or array.shape[2] != 3 or array.shape[0] < 2 or array.shape[1] < 2:
        raise InputError(
            f"control points: expected shape (n_u, n_v, 3) with n_u, n_v >= 2, got {array.shape}"
        )
    if not np.all(np.isfinite(array)):
        raise InputError("control points contain NaN or infinite coordinates")
    array.setflags(write=False)
    return array


def _set_fit_stats(surface) -> None:
    for name in ("fit_rms_mm", "fit_max_mm"):
        value = getattr(surface, name)
        object.__setattr__(surface, name, None if value is None else float(value))


@dataclass(frozen=True, eq=False)
class BezierSurface(_TensorProductSurface):
    """Tensor-product Bezier surface ``S(u, v) = sum_ij c_ij B_i^p(u) B_j^q(v)`` (METHOD.md 4).

    Attributes
    ----------
    control_points : (p + 1, q + 1, 3) float64 ndarray, read-only
        Control net in millimetres; ``control_points[i, j]`` multiplies ``B_i^p(u) B_j^q(v)``.
    fit_rms_mm, fit_max_mm : float or None
        Root-mean-square and largest distance from the fitted grid points to the surface
        at their parameters (set by :func:`fit_bezier`; None after an edit).
    """

    control_points: np.ndarray
    fit_rms_mm: float | None = None
    fit_max_mm: float | None = None

    weights = None

    def __post_init__(self):
        object.__setattr__(self, "control_points", _validated_control_points(self.control_points))
        _set_fit_stats(self)

    @property
    def degree(self) -> tuple[int, int]:
        """``(p, q)``."""
        return self.control_points.shape[0] - 1, self.control_points.shape[1] - 1

    @property
    def knots(self) -> tuple[np.ndarray, np.ndarray]:
        """The equivalent clamped B-spline knot vectors (p + 1 zeros then p + 1 ones)."""
        return bezier_knots(self.degree[0]), bezier_knots(self.degree[1])

    def _basis(self, axis: int, params: np.ndarray, derivative: int) -> np.ndarray:
        return bernstein_matrix(params, self.degree[axis], derivative=derivative)

    def _type_name(self) -> str:
        return "bezier"

    def _reversed_u(self) -> BezierSurface:
        return replace(self, control_points=self.control_points[::-1])


@dataclass(frozen=True, eq=False)
class BSplineSurface(_TensorProductSurface):
    """Tensor-product B-spline surface, rational (NURBS) when ``weights`` are given.

    ``S(u, v) = sum_ij w_ij N_i(u) N_j(v) P_ij / sum_ij w_ij N_i(u) N_j(v)`` (NURBS Book
    eq. 4.15); without weights, ``S = sum_ij N_i(u) N_j(v) P_ij``.

    Attributes
    ----------
    control_points : (n_u, n_v, 3) float64 ndarray, read-only
        Control net in millimetres.
    knots_u, knots_v : float64 ndarray, read-only
        Clamped knot vectors on [0, 1], lengths ``n_u + p + 1`` and ``n_v + q + 1``; the
        degrees follow from them.
    weights : (n_u, n_v) float64 ndarray or None
        Positive weights (NURBS), or None for a polynomial B-spline surface.
    fit_rms_mm, fit_max_mm : float or None
        Fit statistics set by :func:`fit_bspline` (None after an edit).
    """

    control_points: np.ndarray
    knots_u: np.ndarray
    knots_v: np.ndarray
    weights: np.ndarray | None = None
    fit_rms_mm: float | None = None
    fit_max_mm: float | None = None

    def __post_init__(self):
        control_points = _validated_control_points(self.control_points)
        n_u, n_v = control_points.shape[:2]
        object.__setattr__(self, "control_points", control_points)
        for name, count in (("knots_u", n_u), ("knots_v", n_v)):
            knots = np.asarray(getattr(self, name), dtype=np.float64).reshape(-1)
            degree = len(knots) - count - 1
            if degree < 1:
                raise InputError(
                    f"{name}: {len(knots)} knots for {count} control points give no valid degree"
                )
            object.__setattr__(self, name, validate_knots(knots, degree, count, name))
        if self.weights is not None:
            weights = np.broadcast_to(np.asarray(self.weights, dtype=np.float64), (n_u, n_v))
            if not np.all(np.isfinite(weights)) or np.any(weights <= 0):
                raise InputError("NURBS weights must be finite and positive")
            object.__setattr__(self, "weights", _read_only(weights))
        _set_fit_stats(self)

    @property
    def degree(self) -> tuple[int, int]:
        """``(p, q)``."""
        n_u, n_v = self.control_points.shape[:2]
        return len(self.knots_u) - n_u - 1, len(self.knots_v) - n_v - 1

    @property
    def knots(self) -> tuple[np.ndarray, np.ndarray]:
        """``(knots_u, knots_v)``."""
        return self.knots_u, self.knots_v

    def _basis(self, axis: int, params: np.ndarray, derivative: int) -> np.ndarray:
        return basis_matrix(params, self.knots[axis], self.degree[axis], derivative=derivative)

    def _type_name(self) -> str:
        return "bspline" if self.weights is None else "nurbs"

    def _reversed_u(self) -> BSplineSurface:
        weights = None if self.weights is None else self.weights[::-1]
        return replace(
            self, control_points=self.control_points[::-1], knots_u=1.0 - self.knots_u[::-1], weights=weights
        )


def surface_from_dict(data: dict) -> BezierSurface | BSplineSurface:
    """Rebuild a surface from :meth:`~BezierSurface.to_dict` output (e.g. read from a plan file)."""
    if not isinstance(data, dict) or "control_points" not in data:
        raise InputError("surface description: expected a dict with 'type' and 'control_points'")
    kind = data.get("type")
    stats = {"fit_rms_mm": data.get("fit_rms_mm"), "fit_max_mm": data.get("fit_max_mm")}
    if kind == "bezier":
        surface = BezierSurface(data["control_points"], **stats)
        if data.get("knots") is not None:
            for given, expected in zip(data["knots"], surface.knots):
                if not np.array_equal(np.asarray(given, dtype=np.float64), expected):
                    raise InputError(
                        "surface description: a Bezier surface's knots must be p + 1 zeros and ones"
                    )
    elif kind in ("bspline", "nurbs"):
        knots = data.get("knots")
        if knots is None or len(knots) != 2:
            raise InputError("surface description: a B-spline surface needs 'knots': [knots_u, knots_v]")
        weights = data.get("weights")
        if kind == "nurbs" and weights is None:
            raise InputError("surface description: a NURBS surface needs 'weights'")
        surface = BSplineSurface(data["control_points"], knots[0], knots[1], weights, **stats)
    else:
        raise InputError(f"surface description: unknown type {kind!r} (expected bezier, bspline or nurbs)")
    degree = data.get("degree")
    if degree is not None and tuple(int(d) for d in degree) != surface.degree:
        raise InputError(f"surface description: degree {degree} does not match its control points and knots")
    return surface


def fit_bezier(grid, *, degree=(3, 3), params=None) -> BezierSurface:
    """Least-squares Bezier surface through a grid of points (METHOD.md 4).

    Minimises ``sum_kl |G_kl - S(u_k, v_l)|^2``; with fixed parameters the problem
    separates into ``C = pinv(Bu) G pinv(Bv)^T`` per coordinate, solved as two
    least-squares problems (SVD-based ``lstsq``, never the normal equations).

    Parameters
    ----------
    grid : FilledGrid or (n1, n2, 3) array_like of float
        Points in millimetres (e.g. :func:`liverplan.stages.filling.fill_contour`).
    degree : (int, int)
        ``(p, q)``, each >= 1; the grid needs ``n1 >= p + 1`` and ``n2 >= q + 1``.
    params : ((n1,), (n2,)) pair of array_like, optional
        Parameters in [0, 1] of the grid rows and columns. Default: those of a
        FilledGrid (``grid.u``, ``grid.v``), else uniform.

    Returns
    -------
    BezierSurface
        With ``fit_rms_mm`` and ``fit_max_mm`` (distances at the grid parameters).
    """
    points, u, v = grid_and_params(grid, params)
    p, q = int_pair(degree, "degree", minimum=1)
    _check_size(points, (p + 1, q + 1), "degree", (p, q))
    n1, n2 = points.shape[:2]  # pseudo-inverses cached per parameters (a filled grid's: uniform)
    (bu, pinv_u), (bv, pinv_v) = bernstein_fit_basis(u.tobytes(), p), bernstein_fit_basis(v.tobytes(), q)
    with single_threaded_blas():  # products with 4 rows or columns: small matrices
        control = np.matmul(pinv_v, (pinv_u @ points.reshape(n1, -1)).reshape(p + 1, n2, 3))
        fitted = (bu @ np.matmul(bv, control).reshape(p + 1, -1)).reshape(points.shape)
    return _with_distances(BezierSurface(control), np.linalg.norm(fitted - points, axis=-1))


def fit_bspline(
    grid, *, n_control=(6, 6), degree=(3, 3), weights=None, params=None, knots=None
) -> BSplineSurface:
    """Least-squares tensor-product B-spline (or NURBS) surface (NURBS Book section 9.4).

    Knots are clamped and placed by averaging the parameters (NURBS Book eq. 9.68-9.69) so
    that every span holds data. With weights the rational basis
    ``R_ij = w_ij N_i N_j / sum w N N`` is fixed, so the fit stays linear in the control
    points; separable (rank-one) weights, uniform ones included, keep the separable
    solution, other weights solve the full (n1 n2) x (n_u n_v) system.

    Parameters
    ----------
    grid : FilledGrid or (n1, n2, 3) array_like of float
        Points in millimetres.
    n_control : (int, int)
        Control points per direction, ``degree + 1 <= n_control <= grid size``.
    degree : (int, int)
        ``(p, q)``, each >= 1.
    weights : float or (n_u, n_v) array_like, optional
        NURBS weights (positive). A scalar gives uniform weights (the paper's NURBS
        extension). None gives a polynomial B-spline surface.
    params : pair of arrays, optional
        Grid parameters as in :func:`fit_bezier`.
    knots : pair of arrays, optional
        Explicit clamped knot vectors on [0, 1] (lengths ``n_control + degree + 1``).

    Returns
    -------
    BSplineSurface
        With ``fit_rms_mm`` and ``fit_max_mm``.
    """
    points, u, v = grid_and_params(grid, params)
    p, q = int_pair(degree, "degree", minimum=1)
    n_u, n_v = int_pair(n_control, "n_control", minimum=2)
    if n_u < p + 1 or n_v < q + 1:
        raise InputError(f"n_control {n_control} is too small for degree {(p, q)}: need at least degree + 1")
    _check_size(points, (n_u, n_v), "n_control", (n_u, n_v))
    if knots is None:
        knots_u, knots_v = approximation_knots(u, n_u, p), approximation_knots(v, n_v, q)
    else:
        knots_u = validate_knots(knots[0], p, n_u, "knots_u")
        knots_v = validate_knots(knots[1], q, n_v, "knots_v")
    bu, bv = basis_matrix(u, knots_u, p), basis_matrix(v, knots_v, q)
    with single_threaded_blas():  # the full NURBS system (n1 n2 x n_u n_v) was 8.7x faster on one thread
        return _fit_bspline(points, u, v, bu, bv, knots_u, knots_v, weights)


def _fit_bspline(points, u, v, bu, bv, knots_u, knots_v, weights) -> BSplineSurface:
    """The least squares of :func:`fit_bspline` on its checked inputs (basis matrices ``bu``, ``bv``)."""
    n_u, n_v = bu.shape[1], bv.shape[1]
    if weights is None:
        surface = BSplineSurface(separable_lstsq(points, bu, bv), knots_u, knots_v)
        return _with_fit_stats(surface, points, u, v)
    weights = np.broadcast_to(np.asarray(weights, dtype=np.float64), (n_u, n_v))
    if not np.all(np.isfinite(weights)) or np.any(weights <= 0):
        raise InputError("NURBS weights must be finite and positive")
    row, column = weights[:, 0], weights[0, :] / weights[0, 0]
    if np.allclose(np.outer(row, column), weights, rtol=1e-12, atol=0.0):
        ru = bu * row / (bu @ row)[:, None]
        rv = bv * column / (bv @ column)[:, None]
        control = separable_lstsq(points, ru, rv)
    else:
        basis = np.einsum("ai,bj,ij->abij", bu, bv, weights)
        basis = basis.reshape(len(u) * len(v), n_u * n_v)
        basis /= basis.sum(axis=1, keepdims=True)
        control = full_rank_lstsq(basis, points.reshape(-1, 3)).reshape(n_u, n_v, 3)
    surface = BSplineSurface(control, knots_u, knots_v, weights)
    return _with_fit_stats(surface, points, u, v)


def _check_size(points: np.ndarray, needed: tuple[int, int], what: str, value) -> None:
    n1, n2 = points.shape[:2]
    if n1 < needed[0] or n2 < needed[1]:
        raise InputError(
            f"the grid ({n1} x {n2}) is too small for {what} {value}: it needs at least "
            f"{needed[0]} x {needed[1]} points; fill the contour with a larger shape or lower the {what}"
        )


def _with_fit_stats(surface, points: np.ndarray, u: np.ndarray, v: np.ndarray):
    return _with_distances(surface, np.linalg.norm(surface.evaluate(u, v, grid=True) - points, axis=-1))


def _with_distances(surface, distances: np.ndarray):
    return replace(surface, fit_rms_mm=float(np.sqrt(np.mean(distances**2))), fit_max_mm=float(distances.max()))


@lru_cache(maxsize=64)
def _cached_uniform_basis(degree: int, knots: tuple | None, count: int, derivative: int) -> np.ndarray:
    params = np.linspace(0.0, 1.0, count)
    if knots is None:
        matrix = bernstein_matrix(params, degree, derivative=derivative)
    else:
        matrix = basis_matrix(params, np.array(knots), degree, derivative=derivative)
    matrix.setflags(write=False)
    return matrix
