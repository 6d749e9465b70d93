"""Drag preview: the resection surface and its margin colours while the mouse moves.

A surgeon drags a control point of the resection surface; the surface and its margin
colours must follow at display rate, the exact numbers (:meth:`ResectionPlan.reevaluate`)
follow when the mouse is let go. :class:`DragPreview` is built once from a plan and its
case and then answers each move from precomputed structures::

    preview = DragPreview(plan, case)              # once, when the drag starts (or earlier)
    result = preview.move_control_point(1, 2, xyz)  # each mouse move
    result.mesh                                    # the same vtkPolyData every call, updated in place
    result.distance_mm                             # (n,) signed distance of each vertex to the tumours
    result.risk                                    # (n,) uint8 risk class of each vertex
    plan = plan.with_control_point(1, 2, xyz).reevaluate(case)   # on release: exact numbers

The mesh has the point arrays ``DistanceToTumour_mm`` (active scalars) and
``MarginRisk`` of :func:`liverplan.stages.margins.margin_map`, so the same colour table
(:func:`liverplan.stages.margins.risk_colours`) applies; the mesh and both arrays are marked
modified, so a VTK pipeline showing it redraws. The mesh is the surface's ``mesh_resolution`` grid (no skirt: the skirt
outside the liver carries no margin colour worth showing during a drag).

Accuracy (``Testing/core/test_preview.py`` compares with exact distances on a phantom and
on liver-case-a):

* ``distance_mm`` is within ``tolerance_mm`` (default 0.5 mm) of the exact signed
  distance of :func:`~liverplan.stages.margins.margin_map` for every vertex closer than
  ``range_mm`` (default threshold + uncertainty + 5 mm) to a tumour; farther vertices get
  a value of at least ``range_mm - tolerance_mm`` (they are green either way);
* ``risk`` below the threshold is exact: a vertex is classed "below the margin" (2) or
  "inside a tumour" (3) exactly when its exact signed distance says so (vertices whose
  previewed distance is below ``tolerance_mm`` or within it of the threshold are evaluated
  exactly: a few hundred of 40 000 on liver-case-a while the surface stays outside the
  tumours).

How: once per :class:`DragPreview`, each tumour is voxelised (voxel centres inside the
mesh) at spacing ``s = tolerance_mm / (1/2 + sqrt(3)/2)`` (0.37 mm for 0.5 mm) on a box
covering every point within ``range_mm + tolerance_mm`` of it, and SimpleITK's signed
Maurer distance map gives at each outside voxel centre the distance ``E`` to the nearest
inside voxel centre. The segment to that centre crosses the surface, so ``d <= E``; and
``E <= d + s`` when every surface point has an inside voxel centre within ``s`` (a
tumour regular at the voxel scale: measured ``E - d <= 0.99 s`` on the phantom and on
liver-case-a). Trilinear interpolation of samples of a 1-Lipschitz function errs by at
most the weighted mean distance to the cell's corners, ``sqrt(sum_k t_k (1 - t_k)) s <=
s sqrt(3) / 2`` (Jensen), so the interpolated ``E - s / 2`` is within ``(1/2 + sqrt(3)/2)
s = tolerance_mm`` of ``d`` outside the tumour. Inside a tumour or within the tolerance
of one, the distance is exact. Points outside the box are farther than the range.

The mesh follows a control-point move by a rank-one update of the precomputed basis
matrices (polynomial surfaces): moving control point (i, j) by ``delta`` adds
``B_i(u) B_j(v) delta`` to the points and the same with the derivative bases to the
tangents; rational (NURBS) surfaces and moves of many points are re-meshed in full. A
vertex's shift in such a move is at most ``|B_i(u) B_j(v)| |delta|``; a vertex whose last
field value, less the tolerance and its shifts since, is still beyond the range keeps
that value (distances are 1-Lipschitz), so a frame looks up only the vertices that can
be near a tumour.
"""

from __future__ import annotations

import atexit
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
import SimpleITK as sitk
from vtkmodules.util import numpy_support
from vtkmodules.vtkCommonCore import VTK_UNSIGNED_CHAR, vtkDoubleArray, vtkUnsignedCharArray
from vtkmodules.vtkCommonDataModel import vtkImageData, vtkPolyData
from vtkmodules.vtkImagingStencil import vtkImageStencil, vtkPolyDataToImageStencil

from ..cases.case import Case
from ..errors import InputError
from ..kernels.distance import ClosedSurface, closed_surface, exact_signed, mesh_list
from ..kernels.grids import grid_mesh_views, grid_normals
from .margins import DISTANCE_ARRAY, RISK_ARRAY

__all__ = ["DragPreview", "PreviewResult", "DistanceField", "distance_field", "DEFAULT_TOLERANCE_MM"]

#: Largest error of the previewed distances (mm).
DEFAULT_TOLERANCE_MM = 0.5

#: Voxel spacing of the distance field per millimetre of tolerance (module docstring).
_SPACING_PER_TOLERANCE = 1.0 / (0.5 + np.sqrt(3.0) / 2.0)

#: Moves of more control points than this at once are re-meshed in full.
_RANK_ONE_MOVES = 4

#: Distance fields kept by :func:`distance_field` (tens of MB each: a few tumours' worth).
FIELD_CACHE_SIZE = 4
_fields: OrderedDict = OrderedDict()
# Cached VTK objects go before the interpreter tears VTK down (their order there is undefined).
atexit.register(_fields.clear)


@dataclass(frozen=True, eq=False)
class PreviewResult:
    """One frame of a drag.

    Attributes
    ----------
    mesh : vtkPolyData
        The surface mesh (``mesh_resolution`` grid, LPS mm), the same object on every call
        of one :class:`DragPreview`, updated in place, with point arrays
        ``DistanceToTumour_mm`` (active scalars) and ``MarginRisk``.
    distance_mm : (n,) float64 ndarray
        Signed distance of each mesh vertex to the nearest tumour (negative inside), a
        view of the mesh's array (valid until the next move).
    risk : (n,) uint8 ndarray
        0 beyond threshold + uncertainty, 1 in the uncertainty band, 2 below the margin,
        3 inside a tumour (as :func:`liverplan.stages.margins.margin_map`), a view of the mesh's array.
    surface : BezierSurface or BSplineSurface
        The moved surface (pass it on, or use ``plan.with_control_point`` on release).
    exact_evaluations : int
        Vertices that needed an exact distance in this frame (near the threshold or a
        tumour surface).
    """

    mesh: vtkPolyData
    distance_mm: np.ndarray
    risk: np.ndarray
    surface: object
    exact_evaluations: int


class DistanceField:
    """Signed distance to one closed surface on a regular grid, interpolated trilinearly.

    Parameters
    ----------
    solid : ClosedSurface
        The tumour (LPS mm).
    reach_mm : float
        The box covers every point within this distance of the surface.
    tolerance_mm : float
        Largest error of :meth:`__call__` at points of the box outside the surface
        (module docstring; inside, the values only say "inside").

    Attributes
    ----------
    spacing_mm : float
        Grid spacing ``tolerance_mm / (1/2 + sqrt(3)/2)``.
    origin, shape : (3,) ndarrays
        Grid origin (LPS mm) and node counts along x, y, z.
    """

    def __init__(self, solid: ClosedSurface, *, reach_mm: float, tolerance_mm: float) -> None:
        self.spacing_mm = float(tolerance_mm) * _SPACING_PER_TOLERANCE
        self.reach_mm = float(reach_mm)
        h = self.spacing_mm
        self.origin = solid.low - reach_mm - h
        self.shape = np.ceil((solid.high + reach_mm + h - self.origin) / h).astype(np.int64) + 1
        inside = _voxelise(solid.polydata, self.origin, h, self.shape)
        image = sitk.GetImageFromArray(inside)
        image.SetSpacing((h, h, h))
        field = sitk.SignedMaurerDistanceMap(
            image, insideIsPositive=False, squaredDistance=False, useImageSpacing=True
        )
        # Centred on d: outside, E lies in [d, d + s] at the nodes.
        self.values = sitk.GetArrayViewFromImage(field).astype(np.float32) - np.float32(h / 2.0)
        self._flat = self.values.reshape(-1)
        if not np.any(inside):
            raise InputError("a tumour is thinner than the preview's voxels: no voxel centre inside it")

    def __call__(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Interpolated signed distances (n,) and whether each point is in the box (n,) bool.

        Points outside the box get ``reach_mm`` (they are at least that far)."""
        index = (points - self.origin) / self.spacing_mm
        in_box = np.all((index >= 0) & (index <= self.shape - 1), axis=1)
        values = np.full(len(points), self.reach_mm)
        values[in_box] = _trilinear(self._flat, self.shape, index[in_box])
        return values, in_box


def _trilinear(flat: np.ndarray, shape: np.ndarray, index: np.ndarray) -> np.ndarray:
    """Trilinear interpolation of a (z, y, x) grid (raveled) at (n, 3) x, y, z node coordinates
    inside the grid: eight gathers (scipy's map_coordinates is 5x slower at 40 000 points)."""
    corner = np.minimum(index.astype(np.int64), shape - 2)
    t = (index - corner).astype(np.float32)
    nx, nxy = int(shape[0]), int(shape[0] * shape[1])
    base = corner[:, 0] + nx * corner[:, 1] + nxy * corner[:, 2]
    offsets = np.array([0, 1, nx, nx + 1, nxy, nxy + 1, nxy + nx, nxy + nx + 1])
    c = np.take(flat, base[:, None] + offsets)  # (n, 8) corners, x fastest
    x = c[:, 0::2] + t[:, :1] * (c[:, 1::2] - c[:, 0::2])  # (n, 4): (y, z) = 00, 10, 01, 11
    y = x[:, 0::2] + t[:, 1:2] * (x[:, 1::2] - x[:, 0::2])  # (n, 2): z = 0, 1
    return (y[:, 0] + t[:, 2] * (y[:, 1] - y[:, 0])).astype(np.float64)


class DragPreview:
    """Fast surface and margin colours for control-point drags (see the module docstring).

    Parameters
    ----------
    plan : ResectionPlan
        The plan being edited (its surface, ``parameters.mesh_resolution`` and
        ``parameters.margin_threshold_mm``).
    case : Case
        The plan's case (its tumour meshes).
    uncertainty_mm : float
        Width of the yellow band above the threshold (as :func:`~liverplan.stages.margins.margin_map`).
    tolerance_mm : float
        Largest error of the previewed distances, > 0 (default 0.5 mm); the distance
        fields' voxels are ``0.73 tolerance_mm`` wide.
    range_mm : float, optional
        Distances are accurate up to this; default threshold + uncertainty + 5 mm.
    resolution : (int, int), optional
        Mesh samples; default the plan's ``mesh_resolution``.

    Raises
    ------
    InputError
        A plan without a surface, a case without tumours, or a non-positive tolerance.
    """

    def __init__(
        self,
        plan,
        case: Case,
        *,
        uncertainty_mm: float = 5.0,
        tolerance_mm: float = DEFAULT_TOLERANCE_MM,
        range_mm: float | None = None,
        resolution=None,
    ) -> None:
        if getattr(plan, "surface", None) is None:
            raise InputError("DragPreview needs a plan with a fitted surface (plan_resection first)")
        tumours = mesh_list(case.tumours, "tumours")
        if not tumours:
            raise InputError(
                "DragPreview needs a case with at least one tumour: there is no margin to colour"
            )
        if not np.isfinite(tolerance_mm) or tolerance_mm <= 0:
            raise InputError(f"tolerance_mm must be a positive number of millimetres, got {tolerance_mm}")
        self.surface = plan.surface
        self.resolution = tuple(int(n) for n in (resolution or plan.parameters.mesh_resolution))
        self.threshold_mm = float(plan.parameters.margin_threshold_mm)
        self.uncertainty_mm = float(uncertainty_mm)
        self.tolerance_mm = float(tolerance_mm)
        self.range_mm = (
            float(range_mm) if range_mm is not None else self.threshold_mm + self.uncertainty_mm + 5.0
        )
        self.tumours = tumours
        self._solids = [closed_surface(mesh, f"tumour {k + 1}") for k, mesh in enumerate(tumours)]
        reach = self.range_mm + self.tolerance_mm
        self._fields = [distance_field(s, reach_mm=reach, tolerance_mm=tolerance_mm) for s in self._solids]
        self.mesh = self.surface.mesh(self.resolution)
        self._points, self._normals = grid_mesh_views(self.mesh, *self.resolution)
        self._tangents = None  # (du, dv) of the current polynomial surface, for rank-one moves
        # Per vertex: a lower bound of its distance when its field value was last taken, and
        # how far it may have moved since (rank-one moves; _colour).
        self._field_lower = np.full(self.mesh.GetNumberOfPoints(), -np.inf)
        self._moved_mm = np.zeros(self.mesh.GetNumberOfPoints())
        count = self.mesh.GetNumberOfPoints()
        distance_array, self._distance = _new_array(count, DISTANCE_ARRAY, vtkDoubleArray)
        risk_array, self._risk = _new_array(count, RISK_ARRAY, vtkUnsignedCharArray)
        self.mesh.GetPointData().AddArray(risk_array)
        self.mesh.GetPointData().AddArray(distance_array)
        self.mesh.GetPointData().SetActiveScalars(DISTANCE_ARRAY)
        self._last = self._colour(self.surface)

    @property
    def result(self) -> PreviewResult:
        """The current frame (the plan's surface until the first move)."""
        return self._last

    def move_control_point(self, i: int, j: int, position) -> PreviewResult:
        """Move control point (i, j) of the current surface to ``position`` (3 floats, LPS mm).

        Moves accumulate: each call starts from the surface of the previous one.
        """
        return self.set_surface(self.surface.with_control_point(i, j, position))

    def set_surface(self, surface) -> PreviewResult:
        """Show another surface (e.g. the net as edited, or refitted after the reference
        points moved); its mesh replaces the displayed one in place, by rank-one updates
        when only a few control points of the same polynomial surface moved."""
        moved = self._moved_points(surface)
        shift = None  # how far each vertex may have moved (None: anywhere)
        if moved is None:
            surface.mesh(self.resolution, into=self.mesh)
            self._tangents = None
        elif len(moved):
            shift = self._rank_one(surface, moved)
        else:
            shift = np.zeros(len(self._distance))
        self.surface = surface
        self._last = self._colour(surface, shift)
        return self._last

    def _moved_points(self, surface):
        """Indices (k, 2) of the control points that moved, or None when a full mesh is needed."""
        old = self.surface
        if (
            type(surface) is not type(old)
            or surface.weights is not None
            or old.weights is not None
            or surface.control_points.shape != old.control_points.shape
            or any(not np.array_equal(a, b) for a, b in zip(surface.knots, old.knots))
        ):
            return None
        moved = np.argwhere(np.any(surface.control_points != old.control_points, axis=2))
        return moved if len(moved) <= _RANK_ONE_MOVES else None

    def _rank_one(self, surface, moved: np.ndarray) -> None:
        count_u, count_v = self.resolution
        bu, bv = surface._uniform_basis(0, count_u, 0), surface._uniform_basis(1, count_v, 0)
        du_basis, dv_basis = surface._uniform_basis(0, count_u, 1), surface._uniform_basis(1, count_v, 1)
        if self._tangents is None:
            _, du, dv = self.surface._components(bu, bv, du_basis, dv_basis, grid=True)
            self._tangents = (du, dv)
        du, dv = self._tangents
        shift = np.zeros(self.resolution)
        for i, j in moved:
            delta = surface.control_points[i, j] - self.surface.control_points[i, j]
            weight = np.outer(bu[:, i], bv[:, j])
            self._points += weight[..., None] * delta
            shift += np.abs(weight) * float(np.linalg.norm(delta))
            du += np.outer(du_basis[:, i], bv[:, j])[None] * delta[:, None, None]
            dv += np.outer(bu[:, i], dv_basis[:, j])[None] * delta[:, None, None]
        grid_normals(self._points, du, dv, out=self._normals)
        self.mesh.GetPoints().Modified()
        self.mesh.GetPointData().GetNormals().Modified()
        self.mesh.Modified()
        return shift.reshape(-1)

    def _colour(self, surface, shift=None) -> PreviewResult:
        points = self._points.reshape(-1, 3)
        # A vertex whose last field value, less the tolerance and how far it may have moved
        # since, is still beyond the range stays there (distances are 1-Lipschitz): it
        # keeps that value (at least the range) and skips the field's gathers.
        if shift is None:
            self._moved_mm = np.zeros(len(points))
            todo = np.arange(len(points))
        else:
            self._moved_mm += shift
            todo = np.flatnonzero(self._field_lower - self._moved_mm < self.range_mm)
        distance = self._distance.copy()
        found = np.full(len(todo), np.inf)
        for field in self._fields:
            found = np.minimum(found, field(points[todo])[0])
        distance[todo] = found
        self._field_lower[todo] = found - self.tolerance_mm
        self._moved_mm[todo] = 0.0
        # Exact where the sign is in doubt, and where the class "below the margin" is.
        bound = self.tolerance_mm
        doubtful = (distance <= bound) | (np.abs(distance - self.threshold_mm) <= bound)
        exact_index = np.flatnonzero(doubtful)
        if len(exact_index):
            exact = np.full(len(exact_index), np.inf)
            for solid in self._solids:
                exact = np.minimum(exact, exact_signed(solid.distance, points[exact_index]))
            distance[exact_index] = exact
        self._distance[:] = distance
        risk = self._risk
        risk[:] = 0
        risk[distance < self.threshold_mm + self.uncertainty_mm] = 1
        risk[distance < self.threshold_mm] = 2
        risk[distance < 0] = 3
        self.mesh.GetPointData().GetArray(DISTANCE_ARRAY).Modified()
        self.mesh.GetPointData().GetArray(RISK_ARRAY).Modified()
        self.mesh.Modified()
        return PreviewResult(self.mesh, self._distance, self._risk, surface, len(exact_index))


def distance_field(solid: ClosedSurface, *, reach_mm: float, tolerance_mm: float) -> DistanceField:
    """The :class:`DistanceField` of a closed surface, built once and reused (several plans
    or drags on one case share their tumours' fields)."""
    key = (id(solid), float(reach_mm), float(tolerance_mm))
    cached = _fields.get(key)
    if cached is not None and cached[0] is solid:
        _fields.move_to_end(key)
        return cached[1]
    field = DistanceField(solid, reach_mm=reach_mm, tolerance_mm=tolerance_mm)
    _fields[key] = (solid, field)  # the solid is kept: its id is not reused while cached
    while len(_fields) > FIELD_CACHE_SIZE:
        _fields.popitem(last=False)
    return field


def _voxelise(polydata: vtkPolyData, origin: np.ndarray, spacing: float, shape: np.ndarray) -> np.ndarray:
    """(z, y, x) uint8 mask of the grid nodes inside a closed mesh (VTK's stencil scan)."""
    image = vtkImageData()
    image.SetOrigin(*origin)
    image.SetSpacing(spacing, spacing, spacing)
    image.SetDimensions(*(int(n) for n in shape))
    image.AllocateScalars(VTK_UNSIGNED_CHAR, 1)
    image.GetPointData().GetScalars().Fill(1)
    stencil = vtkPolyDataToImageStencil()
    stencil.SetInputData(polydata)
    stencil.SetOutputOrigin(*origin)
    stencil.SetOutputSpacing(spacing, spacing, spacing)
    stencil.SetOutputWholeExtent(image.GetExtent())
    cut = vtkImageStencil()
    cut.SetInputData(image)
    cut.SetStencilConnection(stencil.GetOutputPort())
    cut.ReverseStencilOff()
    cut.SetBackgroundValue(0)
    cut.Update()
    scalars = cut.GetOutput().GetPointData().GetScalars()
    return numpy_support.vtk_to_numpy(scalars).reshape(tuple(int(n) for n in shape[::-1])).copy()


def _new_array(count: int, name: str, kind):
    array = kind()
    array.SetName(name)
    array.SetNumberOfComponents(1)
    array.SetNumberOfTuples(count)
    return array, numpy_support.vtk_to_numpy(array)
