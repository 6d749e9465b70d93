"""Triangle meshes of structured (u, v) grids: triangles, texture coordinates, normals.

A grid mesh has ``count_u * count_v`` points (vertex ``i * count_v + j`` at the uniform
parameters ``(u_i, v_j)``) and ``2 (count_u - 1) (count_v - 1)`` triangles; it is what
:meth:`liverplan.stages.surface.BezierSurface.mesh` returns. The parts that do not depend
on the surface (cells, texture coordinates) are built once per resolution and shared.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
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
from .bspline import bernstein_matrix
from .geometry import polydata_from_arrays

__all__ = [
    "grid_triangles",
    "grid_tcoords",
    "grid_mesh",
    "grid_mesh_views",
    "grid_normals",
    "unit_grid_normals",
    "polynomial_mesh",
    "GRID_SHAPE_ARRAY",
]

#: Name of the field data array of a grid mesh holding its (count_u, count_v).
GRID_SHAPE_ARRAY = "GridShape"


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

    The triangles (:func:`grid_triangles`) and the texture coordinates ("TCoords",
    ``(u, v)`` of :func:`grid_tcoords`) do not depend on the surface: they are built once
    per resolution and shared by every mesh of that resolution (treat them as read-only;
    a ``DeepCopy`` of the mesh gives it its own). Points and "Normals" are new arrays,
    allocated, not initialised. The field data array "GridShape" holds ``(count_u, count_v)``.

    Returns
    -------
    polydata : vtkPolyData
    points : (count_u, count_v, 3) float64 ndarray
    normals : (count_u, count_v, 3) float32 ndarray
        Writeable views of the mesh's point and normal arrays (vertex ``i * count_v + j``).
    """
    cells, tcoords = _mesh_templates(count_u, count_v)
    polydata = vtkPolyData()
    vtk_points, points = _new_vtk_array(count_u * count_v, 3)
    polydata.SetPoints(vtkPoints())
    polydata.GetPoints().SetData(vtk_points)
    polydata.SetPolys(cells)
    vtk_normals, normals = _new_vtk_array(count_u * count_v, 3, "Normals", vtkFloatArray)
    polydata.GetPointData().SetNormals(vtk_normals)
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
    See :func:`unit_grid_normals`, which does the normalisation and the repair.
    """
    normals = np.empty(points.shape)
    normals[..., 0] = du[1] * dv[2] - du[2] * dv[1]
    normals[..., 1] = du[2] * dv[0] - du[0] * dv[2]
    normals[..., 2] = du[0] * dv[1] - du[1] * dv[0]
    unit_grid_normals(points, normals, out=out)


def unit_grid_normals(points: np.ndarray, normals: np.ndarray, *, out: np.ndarray) -> None:
    """Normalise the vertex normals (R_u, R_v, 3) of a grid mesh into ``out``, repairing the boundary ring.

    ``normals`` (float64, not normalised: ``S_u x S_v``) is overwritten where repaired.
    Where the analytic normal is undefined, or opposes the normal of the vertex's cell
    on the boundary ring, the cell's normal is used: at the corners of a patch spanning
    a smooth contour ``S_u`` and ``S_v`` are antiparallel, so there the analytic normal
    has no reliable direction (corners always take their cell's).
    """
    x, y, z = normals[..., 0], normals[..., 1], normals[..., 2]
    length = x * x
    length += y * y
    length += z * z
    np.sqrt(length, out=length)
    _repair_mesh_normals(points, normals, length)
    np.divide(normals, length[..., None], out=out)


def _repair_mesh_normals(points: np.ndarray, normals: np.ndarray, length: np.ndarray) -> None:
    """Replace undefined or cell-contradicting vertex normals (in place) by their cell's.

    ``points`` (R_u, R_v, 3); ``normals`` (R_u, R_v, 3) not normalised; ``length`` their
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
    bad = replace_always | (np.einsum("ik,ik->i", normals[i, j], cells) <= 0.0)
    normals[i[bad], j[bad]] = cells[bad]
    length[i[bad], j[bad]] = np.linalg.norm(cells[bad], axis=1)


def polynomial_mesh(
    control: np.ndarray, bases, points: np.ndarray, normals: np.ndarray, *, bezier: bool
) -> None:
    """Points and unit normals of a polynomial tensor-product surface's mesh, into (R_u, R_v, 3) views.

    Parameters
    ----------
    control : (n_u, n_v, 3) float ndarray
        Control net (millimetres).
    bases : tuple of 4 ndarrays
        Basis matrices at the mesh's u and v parameters, (R_u, n_u) and (R_v, n_v), then
        their first derivatives.
    points, normals : (R_u, R_v, 3) float ndarrays
        Receive the points and the unit normals (see :func:`unit_grid_normals`).
    bezier : bool
        The net is a Bezier patch's (Bernstein bases at uniform parameters, degree
        ``n - 1``): its normals come from the normal polynomial.

    Notes
    -----
    Every grid is one matrix product into its (R_u, R_v * 3) layout: ``S = Bu @ E`` with
    ``E[i, l] = sum_j Bv[l, j] C[i, j]`` (a (n_u, R_v, 3) product of the small net), so
    the points land in the mesh's own array. A Bezier patch's normal field ``S_u x S_v``
    is itself a polynomial of degree (2p - 1, 2q - 1): its Bernstein coefficients come
    from 2p x 2q samples, and the normals are one more product of that size, with no
    derivative grids and no cross products over the mesh.
    """
    bu, bv, du, dv = bases
    count_u, count_v = points.shape[:2]
    along_v = np.matmul(bv, control)  # (n_u, R_v, 3)
    np.matmul(bu, along_v.reshape(len(control), -1), out=points.reshape(count_u, -1))
    if bezier:
        p, q = control.shape[0] - 1, control.shape[1] - 1
        coefficients = _normal_coefficients(control)  # (2p, 2q, 3)
        field = _uniform_bernstein(2 * p - 1, count_u, 0) @ np.matmul(
            _uniform_bernstein(2 * q - 1, count_v, 0), coefficients
        ).reshape(2 * p, -1)
    else:
        s_u = (du @ along_v.reshape(len(control), -1)).reshape(count_u, count_v, 3)
        s_v = (bu @ np.matmul(dv, control).reshape(len(control), -1)).reshape(count_u, count_v, 3)
        field = np.cross(s_u, s_v)
    unit_grid_normals(points, field.reshape(count_u, count_v, 3), out=normals)


def _normal_coefficients(control: np.ndarray) -> np.ndarray:
    """Bernstein coefficients (2p, 2q, 3) of ``S_u x S_v`` of the Bezier patch of a (p + 1, q + 1, 3) net."""
    p, q = control.shape[0] - 1, control.shape[1] - 1
    bu, du = (_uniform_bernstein(p, 2 * p, d) for d in (0, 1))
    bv, dv = (_uniform_bernstein(q, 2 * q, d) for d in (0, 1))
    s_u = du @ np.matmul(bv, control).reshape(p + 1, -1)
    s_v = bu @ np.matmul(dv, control).reshape(p + 1, -1)
    samples = np.cross(s_u.reshape(2 * p, 2 * q, 3), s_v.reshape(2 * p, 2 * q, 3))
    inverse_u, inverse_v = _inverse_bernstein(2 * p - 1), _inverse_bernstein(2 * q - 1)
    return (inverse_u @ np.matmul(inverse_v, samples).reshape(2 * p, -1)).reshape(2 * p, 2 * q, 3)


@lru_cache(maxsize=32)
def _uniform_bernstein(degree: int, count: int, derivative: int) -> np.ndarray:
    """Bernstein matrix (count, degree + 1) (or a derivative) at ``count`` uniform parameters, read-only."""
    matrix = bernstein_matrix(np.linspace(0.0, 1.0, count), degree, derivative=derivative)
    matrix.setflags(write=False)
    return matrix


@lru_cache(maxsize=16)
def _inverse_bernstein(degree: int) -> np.ndarray:
    """Inverse of the Bernstein matrix of ``degree`` at ``degree + 1`` uniform parameters (interpolation)."""
    matrix = np.linalg.inv(bernstein_matrix(np.linspace(0.0, 1.0, degree + 1), degree))
    matrix.setflags(write=False)
    return matrix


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
    """Triangle cells and (u, v) texture coordinates of a grid mesh, shared by its meshes.

    The cells use 32-bit storage and the texture coordinates float32. Not copied: a copy
    per mesh more than doubled the fresh memory a new mesh has to touch.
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
