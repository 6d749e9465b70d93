"""Meshes, points and frames: numpy <-> vtkPolyData, mesh checks, image geometry.

Conventions (DESIGN.md, "Frames and units"): points are ``(n, 3)`` float64 arrays in
millimetres in one world frame; SimpleITK images live in their physical space (LPS).
The only RAS <-> LPS helpers of the core are :func:`lps_to_ras` / :func:`ras_to_lps`
(the Slicer adapters call them; the core itself never changes frame).
"""

from __future__ import annotations

import numpy as np
import SimpleITK as sitk
from vtkmodules.util import numpy_support
from vtkmodules.vtkCommonCore import VTK_UNSIGNED_CHAR, vtkPoints
from vtkmodules.vtkCommonDataModel import vtkCellArray, vtkImageData, vtkPolyData
from vtkmodules.vtkFiltersCore import (
    vtkCleanPolyData,
    vtkDecimatePro,
    vtkPolyDataConnectivityFilter,
    vtkPolyDataNormals,
    vtkReverseSense,
    vtkTriangleFilter,
    vtkWindowedSincPolyDataFilter,
)
from vtkmodules.vtkFiltersGeneral import vtkDiscreteFlyingEdges3D
from vtkmodules.vtkImagingStencil import vtkImageStencil, vtkPolyDataToImageStencil

from ..errors import InputError

__all__ = [
    "LPS_TO_RAS",
    "as_points",
    "polydata_from_arrays",
    "points_of",
    "triangles_of",
    "lines_of",
    "clean_triangulate",
    "edge_counts",
    "is_closed",
    "enclosed_volume_mm3",
    "centre_of_mass",
    "region_volumes_mm3",
    "largest_region",
    "drop_small_regions",
    "split_regions",
    "lps_to_ras",
    "ras_to_lps",
    "flip_frame",
    "index_to_physical_matrix",
    "physical_to_index",
    "index_to_physical",
    "surface_from_label",
    "label_from_surface",
    "grid_around",
]

#: Diagonal of the LPS <-> RAS change of frame (its own inverse).
LPS_TO_RAS = np.diag([-1.0, -1.0, 1.0])


def as_points(points, name: str = "points", *, min_count: int = 1) -> np.ndarray:
    """Validate an array of 3D points.

    Parameters
    ----------
    points : (n, 3) array_like of float
        Points in millimetres.
    name : str
        How the caller calls the points, used in the error message.
    min_count : int
        Smallest acceptable n.

    Returns
    -------
    (n, 3) float64 ndarray, a new array (the input is never modified).
    """
    try:
        array = np.array(points, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name}: expected an (n, 3) array of numbers ({exc})") from None
    if array.ndim == 1 and array.shape == (3,) and min_count <= 1:
        array = array.reshape(1, 3)
    if array.ndim != 2 or array.shape[1] != 3:
        raise InputError(f"{name}: expected an (n, 3) array of points, got shape {array.shape}")
    if len(array) < min_count:
        raise InputError(f"{name}: needs at least {min_count} points, got {len(array)}")
    if not np.all(np.isfinite(array)):
        raise InputError(f"{name}: contains NaN or infinite coordinates")
    return array


def polydata_from_arrays(points, triangles=None, *, lines=None) -> vtkPolyData:
    """Build a vtkPolyData from points and triangles (and/or polylines).

    Parameters
    ----------
    points : (n, 3) array_like of float
    triangles : (m, 3) array_like of int, optional
        Vertex indices of each triangle.
    lines : sequence of 1-D int arrays, optional
        Each an ordered polyline of vertex indices (repeat the first index to close it).
    """
    points = as_points(points, min_count=0)
    polydata = vtkPolyData()
    vtk_points = vtkPoints()
    vtk_points.SetData(numpy_support.numpy_to_vtk(points, deep=True))
    polydata.SetPoints(vtk_points)
    if triangles is not None:
        triangles = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
        if len(triangles) and (triangles.min() < 0 or triangles.max() >= len(points)):
            raise InputError("triangles refer to points that do not exist")
        polydata.SetPolys(_cell_array(triangles.ravel(), np.arange(0, 3 * len(triangles) + 1, 3)))
    if lines is not None:
        lines = [np.asarray(line, dtype=np.int64) for line in lines]
        offsets = np.concatenate([[0], np.cumsum([len(line) for line in lines])])
        connectivity = np.concatenate(lines) if lines else np.zeros(0, np.int64)
        polydata.SetLines(_cell_array(connectivity, offsets))
    return polydata


def _cell_array(connectivity: np.ndarray, offsets: np.ndarray) -> vtkCellArray:
    cells = vtkCellArray()
    cells.SetData(
        numpy_support.numpy_to_vtkIdTypeArray(np.ascontiguousarray(offsets, dtype=np.int64), deep=True),
        numpy_support.numpy_to_vtkIdTypeArray(np.ascontiguousarray(connectivity, dtype=np.int64), deep=True),
    )
    return cells


def points_of(polydata: vtkPolyData) -> np.ndarray:
    """The points of a vtkPolyData as a new (n, 3) float64 array."""
    vtk_points = polydata.GetPoints()
    if vtk_points is None or vtk_points.GetNumberOfPoints() == 0:
        return np.zeros((0, 3))
    return numpy_support.vtk_to_numpy(vtk_points.GetData()).astype(np.float64, copy=True)


def triangles_of(polydata: vtkPolyData) -> np.ndarray:
    """The polygons of a vtkPolyData as an (m, 3) int64 array; all must be triangles."""
    polys = polydata.GetPolys()
    if polys is None or polys.GetNumberOfCells() == 0:
        return np.zeros((0, 3), dtype=np.int64)
    offsets = numpy_support.vtk_to_numpy(polys.GetOffsetsArray())
    if np.any(np.diff(offsets) != 3):
        raise InputError("the mesh has polygons that are not triangles: triangulate it first")
    return numpy_support.vtk_to_numpy(polys.GetConnectivityArray()).astype(np.int64).reshape(-1, 3)


def lines_of(polydata: vtkPolyData) -> list[np.ndarray]:
    """The polylines of a vtkPolyData, each an int64 array of point indices."""
    lines = polydata.GetLines()
    if lines is None or lines.GetNumberOfCells() == 0:
        return []
    offsets = numpy_support.vtk_to_numpy(lines.GetOffsetsArray())
    connectivity = numpy_support.vtk_to_numpy(lines.GetConnectivityArray()).astype(np.int64)
    return [connectivity[a:b] for a, b in zip(offsets[:-1], offsets[1:])]


def clean_triangulate(polydata: vtkPolyData, *, tolerance: float = 0.0) -> vtkPolyData:
    """Merge duplicate points, drop degenerate cells and split polygons into triangles."""
    triangulate = vtkTriangleFilter()
    triangulate.SetInputData(polydata)
    triangulate.PassLinesOff()
    triangulate.PassVertsOff()
    clean = vtkCleanPolyData()
    clean.SetInputConnection(triangulate.GetOutputPort())
    clean.SetTolerance(tolerance)
    clean.PointMergingOn()
    clean.ConvertLinesToPointsOff()
    clean.ConvertPolysToLinesOff()
    clean.Update()
    output = vtkPolyData()
    output.ShallowCopy(clean.GetOutput())
    return output


def edge_counts(polydata: vtkPolyData) -> dict[str, int]:
    """Count the boundary (one triangle) and non-manifold (three or more) edges."""
    triangles = triangles_of(polydata)
    if len(triangles) == 0:
        return {"boundary": 0, "non_manifold": 0, "edges": 0}
    edges = np.sort(triangles[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    return {
        "boundary": int(np.sum(counts == 1)),
        "non_manifold": int(np.sum(counts > 2)),
        "edges": int(len(counts)),
    }


def is_closed(polydata: vtkPolyData) -> bool:
    """True when every edge is shared by exactly two triangles (a watertight 2-manifold)."""
    counts = edge_counts(polydata)
    return counts["edges"] > 0 and counts["boundary"] == 0 and counts["non_manifold"] == 0


def _signed_tetra_volumes(points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    a, b, c = (points[triangles[:, k]] for k in range(3))
    return np.einsum("ij,ij->i", a, np.cross(b, c)) / 6.0


def enclosed_volume_mm3(polydata: vtkPolyData) -> float:
    """Volume enclosed by a closed triangle mesh (divergence theorem), in mm^3.

    The absolute value is returned, so the triangles' orientation does not matter as long
    as it is consistent.
    """
    points, triangles = points_of(polydata), triangles_of(polydata)
    if len(triangles) == 0:
        return 0.0
    # Centre the points first: the tetra sum is exact in any origin, but cancellation is not.
    centred = points - points.mean(axis=0)
    return float(abs(_signed_tetra_volumes(centred, triangles).sum()))


def centre_of_mass(polydata: vtkPolyData) -> np.ndarray:
    """Centre of mass of the solid a closed triangle mesh encloses, in mm.

    Falls back to the mean vertex when the mesh encloses no volume (an open patch).
    """
    points, triangles = points_of(polydata), triangles_of(polydata)
    if len(points) == 0:
        raise InputError("the mesh has no points: cannot compute its centre of mass")
    origin = points.mean(axis=0)
    if len(triangles) == 0:
        return origin
    centred = points - origin
    volumes = _signed_tetra_volumes(centred, triangles)
    total = volumes.sum()
    if abs(total) < 1e-12 * max(1.0, np.ptp(centred) ** 3):
        return origin
    # Each tetrahedron (0, a, b, c) has its centroid at (a + b + c) / 4.
    centroids = centred[triangles].sum(axis=1) / 4.0
    return origin + (volumes[:, None] * centroids).sum(axis=0) / total


def _connected_regions(polydata: vtkPolyData) -> tuple[vtkPolyData, np.ndarray]:
    connectivity = vtkPolyDataConnectivityFilter()
    connectivity.SetInputData(polydata)
    connectivity.SetExtractionModeToAllRegions()
    connectivity.ColorRegionsOn()
    connectivity.Update()
    output = connectivity.GetOutput()
    # The filter always labels points; cell labels are not written for every input, so a
    # triangle takes the region of its first vertex (all three share it).
    region_of_point = numpy_support.vtk_to_numpy(output.GetPointData().GetArray("RegionId"))
    triangles = triangles_of(output)
    region_of_cell = region_of_point[triangles[:, 0]] if len(triangles) else np.zeros(0, np.int64)
    return output, region_of_cell.astype(np.int64)


def region_volumes_mm3(polydata: vtkPolyData) -> np.ndarray:
    """Enclosed volume of each connected region (in the connectivity filter's order)."""
    output, region_of_cell = _connected_regions(polydata)
    points, triangles = points_of(output), triangles_of(output)
    centred = points - points.mean(axis=0) if len(points) else points
    tetra = _signed_tetra_volumes(centred, triangles)
    n_regions = int(region_of_cell.max()) + 1 if len(region_of_cell) else 0
    return np.abs(np.bincount(region_of_cell, weights=tetra, minlength=n_regions))


def _keep_regions(polydata: vtkPolyData, keep: np.ndarray) -> vtkPolyData:
    output, region_of_cell = _connected_regions(polydata)
    triangles = triangles_of(output)[np.isin(region_of_cell, keep)]
    used, inverse = np.unique(triangles, return_inverse=True)
    return polydata_from_arrays(points_of(output)[used], inverse.reshape(-1, 3))


def largest_region(polydata: vtkPolyData) -> vtkPolyData:
    """The connected region that encloses the largest volume."""
    volumes = region_volumes_mm3(polydata)
    if len(volumes) == 0:
        raise InputError("the mesh has no triangles")
    return _keep_regions(polydata, np.array([int(np.argmax(volumes))]))


def drop_small_regions(polydata: vtkPolyData, *, min_volume_mm3: float = 1.0) -> vtkPolyData:
    """Remove connected regions enclosing less than ``min_volume_mm3`` (slivers, specks)."""
    volumes = region_volumes_mm3(polydata)
    keep = np.flatnonzero(volumes >= min_volume_mm3)
    if len(keep) == 0:
        raise InputError(f"every region of the mesh encloses less than {min_volume_mm3} mm^3")
    if len(keep) == len(volumes):
        return polydata
    return _keep_regions(polydata, keep)


def split_regions(polydata: vtkPolyData, *, min_volume_mm3: float = 1.0) -> list[vtkPolyData]:
    """Each connected region enclosing at least ``min_volume_mm3``, as its own mesh
    (e.g. one mesh per tumour from a file holding several), largest first."""
    volumes = region_volumes_mm3(polydata)
    keep = np.flatnonzero(volumes >= min_volume_mm3)
    keep = keep[np.argsort(-volumes[keep])]
    return [_keep_regions(polydata, np.array([region])) for region in keep]


def lps_to_ras(points) -> np.ndarray:
    """Convert (n, 3) points from LPS to RAS (negate x and y). Its own inverse."""
    return as_points(points) @ LPS_TO_RAS


def ras_to_lps(points) -> np.ndarray:
    """Convert (n, 3) points from RAS to LPS (negate x and y). Its own inverse."""
    return as_points(points) @ LPS_TO_RAS


def flip_frame(polydata: vtkPolyData) -> vtkPolyData:
    """A copy of a mesh converted between LPS and RAS (x and y negated; orientation kept)."""
    matrix = np.eye(4)
    matrix[:3, :3] = LPS_TO_RAS
    return _transform_points(polydata, matrix)


def index_to_physical_matrix(image: sitk.Image) -> np.ndarray:
    """The 4x4 affine taking continuous voxel indices (i, j, k) to physical points (LPS, mm).

    ``p = origin + direction @ diag(spacing) @ index``; this is SimpleITK's convention, so
    ``image.TransformContinuousIndexToPhysicalPoint`` gives the same result.
    """
    direction = np.array(image.GetDirection(), dtype=np.float64).reshape(3, 3)
    matrix = np.eye(4)
    matrix[:3, :3] = direction @ np.diag(image.GetSpacing())
    matrix[:3, 3] = image.GetOrigin()
    return matrix


def index_to_physical(image: sitk.Image, indices) -> np.ndarray:
    """Continuous (i, j, k) indices -> physical points, vectorised."""
    matrix = index_to_physical_matrix(image)
    return np.asarray(indices, dtype=np.float64) @ matrix[:3, :3].T + matrix[:3, 3]


def physical_to_index(image: sitk.Image, points) -> np.ndarray:
    """Physical points -> continuous (i, j, k) indices, vectorised."""
    matrix = index_to_physical_matrix(image)
    return np.linalg.solve(matrix[:3, :3], (as_points(points) - matrix[:3, 3]).T).T


def _transform_points(polydata: vtkPolyData, matrix: np.ndarray) -> vtkPolyData:
    """Apply a 4x4 affine to the points of a mesh; flips triangles if it mirrors."""
    output = vtkPolyData()
    output.DeepCopy(polydata)
    points = points_of(polydata) @ matrix[:3, :3].T + matrix[:3, 3]
    output.GetPoints().SetData(numpy_support.numpy_to_vtk(points, deep=True))
    output.GetPointData().SetNormals(None)
    if np.linalg.det(matrix[:3, :3]) < 0:
        reverse = vtkReverseSense()
        reverse.SetInputData(output)
        reverse.Update()
        output = reverse.GetOutput()
    return output


def _sitk_to_vtk_index_image(array_zyx: np.ndarray) -> vtkImageData:
    """A vtkImageData in voxel-index space (origin 0, spacing 1) holding an array."""
    image = vtkImageData()
    nz, ny, nx = array_zyx.shape
    image.SetDimensions(nx, ny, nz)
    scalars = numpy_support.numpy_to_vtk(np.ascontiguousarray(array_zyx).ravel(), deep=True)
    image.GetPointData().SetScalars(scalars)
    return image


def surface_from_label(
    image: sitk.Image,
    value=1,
    *,
    smoothing_iterations: int = 15,
    pass_band: float = 0.01,
    decimation: float = 0.0,
) -> vtkPolyData:
    """Closed triangle surface of one label, in the image's physical space (the paper's
    model generation: discrete flying edges, windowed-sinc smoothing, decimation).

    Parameters
    ----------
    image : SimpleITK.Image
        Label image; origin, anisotropic spacing and oblique direction are honoured.
    value : int or sequence of int
        The label(s) to extract as one solid (e.g. ``(1, 2)``: parenchyma and tumour).
    smoothing_iterations : int
        Windowed-sinc iterations (0: no smoothing). Windowed sinc barely shrinks.
    pass_band : float
        Windowed-sinc pass band (smaller is smoother).
    decimation : float in [0, 1)
        Fraction of triangles to remove (topology preserved).

    Returns
    -------
    vtkPolyData of triangles, outward normals, closed when the label is.
    """
    if not 0.0 <= decimation < 1.0:
        raise InputError(f"decimation must be in [0, 1), got {decimation}")
    values = np.atleast_1d(np.asarray(value))
    mask = np.isin(sitk.GetArrayViewFromImage(image), values).astype(np.uint8)
    if not mask.any():
        raise InputError(f"the label image has no voxel of value {value}")
    # Pad by one voxel so a label touching the image border still gives a closed surface.
    padded = np.pad(mask, 1)
    flying_edges = vtkDiscreteFlyingEdges3D()
    flying_edges.SetInputData(_sitk_to_vtk_index_image(padded))
    flying_edges.SetValue(0, 1)
    flying_edges.ComputeNormalsOff()
    flying_edges.ComputeGradientsOff()
    last = flying_edges
    if smoothing_iterations > 0:
        smoother = vtkWindowedSincPolyDataFilter()
        smoother.SetInputConnection(last.GetOutputPort())
        smoother.SetNumberOfIterations(smoothing_iterations)
        smoother.SetPassBand(pass_band)
        smoother.BoundarySmoothingOff()
        smoother.FeatureEdgeSmoothingOff()
        smoother.NonManifoldSmoothingOn()
        smoother.NormalizeCoordinatesOn()
        last = smoother
    if decimation > 0:
        decimate = vtkDecimatePro()
        decimate.SetInputConnection(last.GetOutputPort())
        decimate.SetTargetReduction(decimation)
        decimate.PreserveTopologyOn()
        decimate.SplittingOff()
        decimate.BoundaryVertexDeletionOff()
        last = decimate
    last.Update()
    surface = clean_triangulate(last.GetOutput())
    # Padding shifted the indices by one voxel.
    matrix = index_to_physical_matrix(image)
    matrix[:3, 3] -= matrix[:3, :3] @ np.ones(3)
    surface = _transform_points(surface, matrix)
    return _with_outward_normals(surface)


def _with_outward_normals(surface: vtkPolyData) -> vtkPolyData:
    normals = vtkPolyDataNormals()
    normals.SetInputData(surface)
    normals.ConsistencyOn()
    normals.AutoOrientNormalsOn()
    normals.SplittingOff()
    normals.ComputeCellNormalsOff()
    normals.Update()
    output = vtkPolyData()
    output.ShallowCopy(normals.GetOutput())
    return output


def label_from_surface(
    surface: vtkPolyData,
    reference: sitk.Image,
    *,
    value: int = 1,
) -> sitk.Image:
    """Voxelise a closed surface on the grid of a reference image.

    A voxel gets ``value`` when its centre is inside the surface (vtkPolyDataToImageStencil,
    evaluated in voxel-index space, so oblique directions and anisotropic spacing work).

    Returns
    -------
    SimpleITK.Image of UInt8 on the reference grid (0 outside, ``value`` inside).
    """
    size = reference.GetSize()
    inverse = np.linalg.inv(index_to_physical_matrix(reference))
    in_index_space = _transform_points(surface, inverse)
    stencil = vtkPolyDataToImageStencil()
    stencil.SetInputData(in_index_space)
    stencil.SetOutputOrigin(0.0, 0.0, 0.0)
    stencil.SetOutputSpacing(1.0, 1.0, 1.0)
    stencil.SetOutputWholeExtent(0, size[0] - 1, 0, size[1] - 1, 0, size[2] - 1)
    stencil.SetTolerance(0.0)
    blank = vtkImageData()
    blank.SetExtent(0, size[0] - 1, 0, size[1] - 1, 0, size[2] - 1)
    blank.AllocateScalars(VTK_UNSIGNED_CHAR, 1)
    blank.GetPointData().GetScalars().Fill(0)
    to_image = vtkImageStencil()
    to_image.SetInputData(blank)
    to_image.SetStencilConnection(stencil.GetOutputPort())
    to_image.ReverseStencilOn()
    to_image.SetBackgroundValue(value)
    to_image.Update()
    array = numpy_support.vtk_to_numpy(to_image.GetOutput().GetPointData().GetScalars())
    label = sitk.GetImageFromArray(array.reshape(size[2], size[1], size[0]).astype(np.uint8))
    label.CopyInformation(reference)
    return label


def grid_around(
    points,
    spacing_mm,
    *,
    margin_mm: float = 2.0,
) -> sitk.Image:
    """An empty UInt8 image, axis-aligned (identity direction), covering points with a margin."""
    points = as_points(points)
    spacing = np.broadcast_to(np.asarray(spacing_mm, dtype=np.float64), (3,)).copy()
    if np.any(spacing <= 0) or not np.all(np.isfinite(spacing)):
        raise InputError(f"spacing_mm must be positive, got {spacing_mm}")
    low = points.min(axis=0) - margin_mm
    high = points.max(axis=0) + margin_mm
    size = np.ceil((high - low) / spacing).astype(int) + 1
    image = sitk.Image([int(s) for s in size], sitk.sitkUInt8)
    image.SetSpacing(tuple(spacing))
    image.SetOrigin(tuple(low))
    return image


def segments_cross_triangles(start, end, a, b, c) -> np.ndarray:
    """Row-wise closed segment-triangle intersection (Moller & Trumbore 1997), inclusive
    with a relative slack of 1e-9; coplanar pairs count as not crossing."""
    direction = end - start
    edge1, edge2 = b - a, c - a
    p = np.cross(direction, edge2)
    det = np.einsum("ij,ij->i", edge1, p)
    scale = np.linalg.norm(edge1, axis=1) * np.linalg.norm(edge2, axis=1) * np.linalg.norm(direction, axis=1)
    ok = np.abs(det) > 1e-12 * scale
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = start - a
    u = np.einsum("ij,ij->i", s, p) * inv
    q = np.cross(s, edge1)
    v = np.einsum("ij,ij->i", direction, q) * inv
    t = np.einsum("ij,ij->i", edge2, q) * inv
    slack = 1e-9
    return ok & (u >= -slack) & (v >= -slack) & (u + v <= 1 + slack) & (t >= -slack) & (t <= 1 + slack)


def pairs_within(query: np.ndarray, radius: np.ndarray, targets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (query i, target j) with |query_i - target_j| <= radius_i."""
    if len(query) == 0 or len(targets) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    from scipy.spatial import cKDTree

    found = cKDTree(targets).query_ball_point(query, radius)
    counts = np.fromiter((len(f) for f in found), dtype=np.int64, count=len(found))
    if counts.sum() == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    return np.repeat(np.arange(len(query)), counts), np.concatenate([f for f in found if f]).astype(np.int64)
