"""Extending a resection surface past the liver boundary.

The least-squares surface (METHOD.md 4) approximates the contour; it does not interpolate
it, so its edge lies up to ``fit_max_mm`` inside or outside the liver surface. Where the
edge is inside, the region growth of the volumetry would pass round it (a leak) even though
the surgeon's cut is sound. The surface mesh is therefore extended by a skirt: from every
boundary vertex, across the edge (perpendicular to it in the surface's tangent plane, or
along the extraction sphere for a spherical cut), away from the patch, for ``distance_mm``. Only the part of the surface inside the liver counts for volumetry and
margins, so the skirt changes nothing where the edge was already outside.

:func:`extend_edges` continues any triangle mesh (its points and triangles) by one row of
skirt in its tangent plane: the volumetry's ``edge_extension_mm``, before the surface is
scan-converted.
"""

from __future__ import annotations

import numpy as np
from vtkmodules.util import numpy_support
from vtkmodules.vtkCommonDataModel import vtkPolyData

from ..errors import InputError
from ..kernels.geometry import points_of, polydata_from_arrays, triangles_of

__all__ = ["extend_grid_mesh", "grid_boundary", "extend_edges"]


def grid_boundary(count_u: int, count_v: int) -> tuple[np.ndarray, np.ndarray]:
    """The boundary of a structured (u, v) grid as one closed loop of (i, j) indices.

    Returns
    -------
    i, j : (4 (n - 1),) int arrays, in order round the grid, first vertex not repeated.
    """
    top = [(0, j) for j in range(count_v)]
    right = [(i, count_v - 1) for i in range(1, count_u)]
    bottom = [(count_u - 1, j) for j in range(count_v - 2, -1, -1)]
    left = [(i, 0) for i in range(count_u - 2, 0, -1)]
    loop = np.array(top + right + bottom + left)
    return loop[:, 0], loop[:, 1]


def _loop_average(values: np.ndarray, *, window: int) -> np.ndarray:
    """Moving average of (n, 3) values along a closed loop (odd window)."""
    half = window // 2
    return sum(np.roll(values, shift, axis=0) for shift in range(-half, half + 1)) / window


def _outward_directions(edge_points: np.ndarray, normals: np.ndarray, inner_points: np.ndarray) -> np.ndarray:
    """Unit directions in the tangent planes, across the edge, away from the patch.

    ``t x n`` with ``t`` the edge's tangent (central differences along the loop, averaged)
    and ``n`` the unit normal there: perpendicular to the edge, so neighbouring skirt
    columns stay side by side and the skirt cannot turn back over the patch (a direction
    taken from any single point, such as the patch centre or P_I, does for an edge that is
    not star-shaped about that point). One sign for the whole loop (its traversal order is
    consistent): the one pointing from the inner grid row to the edge.
    """
    tangent = _loop_average(np.roll(edge_points, -1, axis=0) - np.roll(edge_points, 1, axis=0), window=9)
    outward = np.cross(tangent, normals)
    length = np.linalg.norm(outward, axis=1, keepdims=True)
    if np.any(length < 1e-12):
        raise InputError("the surface's edge is degenerate: cannot extend it past the liver boundary")
    outward /= length
    if np.sum(outward * (edge_points - inner_points)) < 0:
        outward = -outward
    return outward


def _skirt_on_sphere(edge_points, outward, steps, sphere, contour) -> np.ndarray:
    """Rings on the sphere: from each edge vertex (projected onto the sphere) along the
    great circle that leaves the edge perpendicularly, away from the patch.

    Each great circle goes at least ``steps[-1]`` and, when the contour is given, 5 mm
    further than the vertex's distance to the contour, so the skirt leaves the spherical
    cut wherever the fitted edge fell short of it. Only the sphere and the patch's edge
    decide: the skirt does not depend on where P_I lies on the sphere.
    """
    center = np.asarray(sphere.center)
    radial = sphere.project(edge_points) - center
    radial /= np.linalg.norm(radial, axis=1, keepdims=True)
    tangent = outward - np.sum(outward * radial, axis=1, keepdims=True) * radial
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    reach = np.full(len(edge_points), float(steps[-1]))
    if contour is not None:
        from scipy.spatial import cKDTree

        gap = cKDTree(np.asarray(contour, dtype=np.float64)).query(center + sphere.radius * radial)[0]
        reach = np.maximum(reach, gap + 5.0)
    # A quarter of a great circle at most: further on, the skirt would turn back towards P_E.
    end = np.minimum(reach / sphere.radius, 0.5 * np.pi)
    angles = (steps / steps[-1])[:, None] * end[None, :]
    return center + sphere.radius * (
        np.cos(angles)[..., None] * radial[None] + np.sin(angles)[..., None] * tangent[None]
    )


def extend_grid_mesh(
    mesh: vtkPolyData,
    resolution: tuple[int, int],
    distance_mm: float,
    *,
    rings: int = 4,
    sphere=None,
    pole=None,
    contour=None,
) -> vtkPolyData:
    """A surface mesh with a skirt of ``rings`` rows of triangles round its boundary.

    Parameters
    ----------
    mesh : vtkPolyData
        A structured surface mesh as made by ``surface.mesh(resolution)``: point
        ``i * R_v + j`` at grid position (i, j), with a "Normals" point array.
    resolution : (R_u, R_v)
    distance_mm : float
        How far the skirt reaches beyond the edge (0: the mesh is returned unchanged).
    rings : int
        Rows of the skirt (its triangles stay close to the grid's own size).
    sphere : liverplan.stages.filling.Sphere, optional
        For a spherical cut (METHOD.md 1a): the skirt lies on this sphere, so it leaves the
        liver exactly where the sphere does, along the contour, whatever the angle between
        the surface and the liver there.
    pole : optional
        Accepted for compatibility and ignored: the skirt follows the edge itself, so the
        result depends on the sphere only, not on which of its points was P_I.
    contour : (m, 3) float, optional
        With ``sphere``: the resection contour; every skirt column reaches 5 mm further
        than its edge vertex's distance to the contour (the fitted edge can fall far short
        of a wavy contour).

    Returns
    -------
    vtkPolyData of triangles with "Normals" (the skirt takes its edge's normals) and
    "TCoords" (the edge's (u, v)); winding follows the surface's normals.
    """
    if distance_mm < 0 or not np.isfinite(distance_mm):
        raise InputError(f"extension distance must be a non-negative number of mm, got {distance_mm}")
    if distance_mm == 0:
        return mesh
    count_u, count_v = (int(r) for r in resolution)
    points = points_of(mesh)
    if len(points) != count_u * count_v:
        raise InputError(f"the mesh has {len(points)} points, not the {count_u} x {count_v} of its grid")
    normals = numpy_support.vtk_to_numpy(mesh.GetPointData().GetArray("Normals")).astype(np.float64)
    tcoords_array = mesh.GetPointData().GetArray("TCoords")
    i, j = grid_boundary(count_u, count_v)
    edge = i * count_v + j
    # Normals are averaged along the loop first: at the patch corners the grid degenerates
    # and its own normals are unreliable.
    edge_points = points[edge]
    edge_normals = _loop_average(normals[edge], window=9)
    edge_normals /= np.linalg.norm(edge_normals, axis=1, keepdims=True)
    inner = np.clip(i, 1, count_u - 2) * count_v + np.clip(j, 1, count_v - 2)
    steps = np.arange(1, rings + 1) * (distance_mm / rings)
    if sphere is not None:
        radial = sphere.project(edge_points) - np.asarray(sphere.center)
        radial /= np.linalg.norm(radial, axis=1, keepdims=True)
        outward = _outward_directions(edge_points, radial, points[inner])
        skirt = _skirt_on_sphere(edge_points, outward, steps, sphere, contour)
    else:
        outward = _outward_directions(edge_points, edge_normals, points[inner])
        skirt = edge_points[None, :, :] + steps[:, None, None] * outward[None, :, :]
    all_points = np.vstack([points, skirt.reshape(-1, 3)])

    loop = len(edge)
    rows = np.vstack([edge[None, :], len(points) + np.arange(rings * loop).reshape(rings, loop)])
    a, b = rows[:-1], rows[1:]
    a_next, b_next = np.roll(a, -1, axis=1), np.roll(b, -1, axis=1)
    skirt_triangles = np.concatenate(
        [np.stack([a, a_next, b_next], axis=-1).reshape(-1, 3), np.stack([a, b_next, b], axis=-1).reshape(-1, 3)]
    )
    # Wind the skirt like the surface: compare one skirt triangle's normal with its edge's.
    first = all_points[skirt_triangles[0]]
    if np.dot(np.cross(first[1] - first[0], first[2] - first[0]), edge_normals[0]) < 0:
        skirt_triangles = skirt_triangles[:, ::-1]
    extended = polydata_from_arrays(all_points, np.vstack([triangles_of(mesh), skirt_triangles]))
    normal_array = numpy_support.numpy_to_vtk(np.vstack([normals, np.tile(edge_normals, (rings, 1))]), deep=True)
    normal_array.SetName("Normals")
    extended.GetPointData().SetNormals(normal_array)
    if tcoords_array is not None:
        tcoords = numpy_support.vtk_to_numpy(tcoords_array)
        tcoord_array = numpy_support.numpy_to_vtk(np.vstack([tcoords, np.tile(tcoords[edge], (rings, 1))]), deep=True)
        tcoord_array.SetName("TCoords")
        extended.GetPointData().SetTCoords(tcoord_array)
    return extended


def extend_edges(
    points: np.ndarray, triangles: np.ndarray, distance_mm: float
) -> tuple[np.ndarray, np.ndarray]:
    """The mesh with a skirt continuing it beyond its boundary by ``distance_mm``.

    Each boundary edge a -> b (used by one triangle, oriented as in it) is pushed along
    ``t x n``: t its direction, n the area-weighted normal of the triangles within three
    median edge lengths (so the thin, folded cells at the corners of a patch spanning a
    smooth contour do not decide). For a consistently wound mesh that is the outward
    direction in the surface's tangent plane. A boundary vertex moves along the mitre of
    its two edges (at most twice the distance), so the skirt closes at sharp corners; its
    triangles are wound like their neighbours. A first-order (tangent) continuation: it
    lets a surface whose edge lies on the liver surface, up to fitting error, cut through
    the voxelised liver.
    """
    if distance_mm <= 0:
        return points, triangles
    from scipy.spatial import cKDTree

    directed = triangles[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    ordered = np.sort(directed, axis=1)
    base = int(triangles.max()) + 1
    _, inverse, counts = np.unique(
        ordered[:, 0] * base + ordered[:, 1], return_inverse=True, return_counts=True
    )
    edges = directed[counts[inverse] == 1]
    if len(edges) == 0:
        return points, triangles
    corners = points[triangles]
    cross = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])  # 2 x area x normal
    lengths = np.linalg.norm(corners - np.roll(corners, 1, axis=1), axis=2)
    radius = 3.0 * float(np.median(lengths))
    start, end = points[edges[:, 0]], points[edges[:, 1]]
    found = cKDTree(corners.mean(axis=1)).query_ball_point(0.5 * (start + end), radius)
    counts_found = np.fromiter((len(f) for f in found), dtype=np.int64, count=len(found))
    owner = np.repeat(np.arange(len(edges)), counts_found)
    normal = np.zeros((len(edges), 3))
    if counts_found.sum():
        np.add.at(normal, owner, cross[np.concatenate([f for f in found if f]).astype(np.int64)])
    outward = np.cross(end - start, normal)
    size = np.linalg.norm(outward, axis=1, keepdims=True)
    outward = np.divide(outward, size, out=np.zeros_like(outward), where=size > 1e-300)
    vertices, slot = np.unique(edges.ravel(), return_inverse=True)
    per_slot = np.repeat(outward, 2, axis=0)
    mitre = np.zeros((len(vertices), 3))
    np.add.at(mitre, slot, per_slot)
    norm = np.linalg.norm(mitre, axis=1, keepdims=True)
    mitre = np.divide(mitre, norm, out=np.zeros_like(mitre), where=norm > 1e-12)
    # Stretch along the mitre so that each edge moves by the full distance (capped at 2x).
    cosine = np.ones(len(vertices))
    np.minimum.at(cosine, slot, np.einsum("ij,ij->i", mitre[slot], per_slot))
    stretch = np.where(norm[:, 0] > 1e-12, 1.0 / np.clip(cosine, 0.5, 1.0), 0.0)
    moved = points[vertices] + distance_mm * stretch[:, None] * mitre
    new_index = len(points) + slot.reshape(-1, 2)
    a, b = edges[:, 0], edges[:, 1]
    a2, b2 = new_index[:, 0], new_index[:, 1]
    skirt = np.concatenate([np.stack([b, a, a2], 1), np.stack([b, a2, b2], 1)])
    return np.concatenate([points, moved]), np.concatenate([triangles, skirt])
