"""Resected and remnant volumes of a planned cut (METHOD.md section 5).

The resection surface is written into a copy of the liver label image as a barrier label
above every other label; a SimpleITK connected-threshold growth from the tumours (or from
given seeds) through parenchyma and tumour voxels then fills the part to resect. Three
properties make the numbers trustworthy (docs/algorithms.md, "Volumetry"):

* the barrier is gap-free for the growth's face connectivity at any surface orientation and
  any grid (origin, anisotropic spacing, oblique direction): it is an exact scan conversion
  of the triangles along the three index axes, not a point sampling;
* every barrier voxel is given to the side its centre lies on, so that
  resected + remnant = total, exactly, in voxels;
* a growth that reaches both sides of the surface at the same place (the surface does not
  cut through the parenchyma) raises :class:`~liverplan.errors.ResectionLeakError`; no
  number is returned then.

Label convention (:mod:`liverplan.case`): 0 background, ``liver_value`` (1) parenchyma,
values above it tumours. The liver's total volume holds the tumours; tumour voxels are
resected with the tumour and their volume is also reported on its own.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import SimpleITK as sitk
import vtk

from .errors import InputError, InvalidPlanError, ResectionLeakError, TumourCutError
from .geometry import (
    clean_triangulate,
    index_to_physical,
    index_to_physical_matrix,
    label_from_surface,
    physical_to_index,
    points_of,
    triangles_of,
)

__all__ = ["Volumetry", "resection_volumes", "barrier_mask", "surface_crossings", "SurfaceCrossings"]

log = logging.getLogger(__name__)

#: For the scan along index axis a, the two other axes (b, c) in cyclic order, so that the
#: 2D cross product in (b, c) is the a-component of the triangle's normal.
_OTHER_AXES = ((1, 2), (2, 0), (0, 1))
#: Barycentric slack of the inclusive point-in-triangle test (relative to the triangle),
#: far above rounding: a lattice line on a shared edge or vertex is taken by every triangle.
_BARYCENTRIC_SLACK = 1e-9
#: A crossing this close (in voxels) to a voxel centre is on that centre.
_ON_CENTRE = 1e-9
#: Candidate (triangle, lattice line) pairs evaluated at once, to bound memory.
_CHUNK = 2_000_000
#: The remnant must hold at least this fraction of the liver, or the cut separates nothing.
_MIN_REMNANT_FRACTION = 0.01


@dataclass(frozen=True)
class Volumetry:
    """Volumes of a planned resection.

    Attributes
    ----------
    resected_ml, remnant_ml, total_ml : float
        Millilitres. ``total`` is every liver voxel (parenchyma and tumour);
        ``resected + remnant = total`` exactly (in voxels: ``resected_voxels +
        remnant_voxels == total_voxels``).
    tumour_ml : float
        Tumour volume (voxels above ``liver_value``, and inside the given tumour meshes),
        included in ``resected_ml``.
    remnant_percent : float
        ``100 * remnant / total`` (METHOD.md section 5).
    resected_voxels, remnant_voxels, total_voxels : int
    resected_mask, remnant_mask : SimpleITK.Image
        UInt8 masks (1 inside) on the label image's grid.
    seeds_used : (n, 3) float ndarray
        Physical centres (LPS, mm) of the voxels the growth started from.
    barrier_voxels : int
        Liver voxels the resection surface was rasterised into (then given to a side).
    warnings : tuple of str
        Things the user should know that do not invalidate the numbers.
    """

    resected_ml: float
    remnant_ml: float
    total_ml: float
    tumour_ml: float
    remnant_percent: float
    resected_voxels: int
    remnant_voxels: int
    total_voxels: int
    resected_mask: sitk.Image
    remnant_mask: sitk.Image
    seeds_used: np.ndarray
    barrier_voxels: int
    warnings: tuple[str, ...] = ()


class SurfaceCrossings(NamedTuple):
    """Crossings of a triangle mesh with the axis-aligned segments joining face-neighbour
    voxel centres of a grid (continuous index space, one row per crossing).

    Attributes
    ----------
    axis : (h,) int ndarray
        Index axis of the segment: 0 = i, 1 = j, 2 = k (SimpleITK order).
    index : (h, 3) float ndarray
        The crossing point in continuous (i, j, k) indices.
    sign : (h,) int ndarray
        +1 when the triangle's normal (physical space, right-hand winding) points towards
        increasing index along ``axis``, -1 otherwise.
    on_centre : (h,) bool ndarray
        The crossing is (within 1e-9 voxel) a voxel centre.
    marked : (h, 3) int ndarray
        The (i, j, k) voxel made barrier for this crossing: the centre itself when
        ``on_centre``, else the segment's end on the positive side of the triangle.
    """

    axis: np.ndarray
    index: np.ndarray
    sign: np.ndarray
    on_centre: np.ndarray
    marked: np.ndarray


def _as_triangle_mesh(surface) -> tuple[np.ndarray, np.ndarray]:
    if not isinstance(surface, vtk.vtkPolyData):
        raise InputError(
            f"the resection surface must be a vtkPolyData triangle mesh, got {type(surface).__name__}"
        )
    try:
        triangles = triangles_of(surface)
    except InputError:
        surface = clean_triangulate(surface)
        triangles = triangles_of(surface)
    points = points_of(surface)
    if len(triangles) == 0:
        raise InputError("the resection surface has no triangles")
    if not np.all(np.isfinite(points)):
        raise InputError("the resection surface has NaN or infinite coordinates")
    return points, triangles


def surface_crossings(
    index_points: np.ndarray, triangles: np.ndarray, size, *, flip: bool = False
) -> SurfaceCrossings:
    """Scan-convert triangles along the three index axes of a grid.

    For every index axis a and every lattice line parallel to it (integer coordinates in
    the two other axes, inside the grid), the points where the line pierces a triangle:
    a 2D inclusive point-in-triangle test of the line's foot in the triangle's projection
    along a, then barycentric interpolation of the a-coordinate. Triangles parallel to a
    (zero projected area) are skipped for that axis only. This is the exact set of
    segment-triangle crossings the barrier needs (docs/algorithms.md, "Volumetry").

    Parameters
    ----------
    index_points : (n, 3) float ndarray
        Mesh vertices in continuous (i, j, k) indices of the grid.
    triangles : (m, 3) int ndarray
    size : (3,) int
        Grid size (n_i, n_j, n_k); lines and marked voxels outside it are dropped.
    flip : bool
        The index-to-physical map mirrors (negative determinant): flip the signs so that
        they refer to the physical normal.
    """
    size = np.asarray(size, dtype=np.int64)
    corners = index_points[triangles]  # (m, 3 vertices, 3 coords)
    results = []
    for axis, (b, c) in enumerate(_OTHER_AXES):
        results.append(_scan_axis(corners, axis, b, c, size, -1 if flip else 1))
    return SurfaceCrossings(*(np.concatenate([r[field] for r in results]) for field in range(5)))


def _scan_axis(corners, axis, b, c, size, orientation):
    pa, pb, pc = corners[:, :, axis], corners[:, :, b], corners[:, :, c]
    e1b, e1c = pb[:, 1] - pb[:, 0], pc[:, 1] - pc[:, 0]
    e2b, e2c = pb[:, 2] - pb[:, 0], pc[:, 2] - pc[:, 0]
    area = e1b * e2c - e1c * e2b
    scale = np.maximum(np.abs(e1b) + np.abs(e1c), np.abs(e2b) + np.abs(e2c))
    slack = 1e-9 * scale + 1e-12
    low_b = np.maximum(np.ceil(pb.min(axis=1) - slack), 0).astype(np.int64)
    high_b = np.minimum(np.floor(pb.max(axis=1) + slack), size[b] - 1).astype(np.int64)
    low_c = np.maximum(np.ceil(pc.min(axis=1) - slack), 0).astype(np.int64)
    high_c = np.minimum(np.floor(pc.max(axis=1) + slack), size[c] - 1).astype(np.int64)
    useful = (
        (np.abs(area) > 1e-14 * scale**2)
        & (high_b >= low_b)
        & (high_c >= low_c)
        & (pa.max(axis=1) >= -1.0)
        & (pa.min(axis=1) <= size[axis])
    )
    kept = np.flatnonzero(useful)
    count_c = high_c[kept] - low_c[kept] + 1
    counts = (high_b[kept] - low_b[kept] + 1) * count_c
    outputs = []
    ends = np.cumsum(counts)
    start = 0
    while start < len(kept):
        # Chunks of whole triangles holding about _CHUNK candidate lines.
        base = ends[start - 1] if start else 0
        stop = max(start + 1, int(np.searchsorted(ends, base + _CHUNK, side="right")))
        chunk = kept[start:stop]
        chunk_counts = counts[start:stop]
        tri = np.repeat(np.arange(len(chunk)), chunk_counts)
        offset = np.arange(len(tri)) - np.repeat(np.cumsum(chunk_counts) - chunk_counts, chunk_counts)
        nc = count_c[start:stop][tri]
        t_ids = chunk[tri]
        line_b = low_b[t_ids] + offset // nc
        line_c = low_c[t_ids] + offset % nc
        qb = line_b - pb[t_ids, 0]
        qc = line_c - pc[t_ids, 0]
        inv = 1.0 / area[t_ids]
        l1 = (qb * e2c[t_ids] - qc * e2b[t_ids]) * inv
        l2 = (e1b[t_ids] * qc - e1c[t_ids] * qb) * inv
        inside = (
            (l1 >= -_BARYCENTRIC_SLACK) & (l2 >= -_BARYCENTRIC_SLACK) & (l1 + l2 <= 1.0 + _BARYCENTRIC_SLACK)
        )
        t_ids, line_b, line_c, l1, l2 = t_ids[inside], line_b[inside], line_c[inside], l1[inside], l2[inside]
        t = pa[t_ids, 0] + l1 * (pa[t_ids, 1] - pa[t_ids, 0]) + l2 * (pa[t_ids, 2] - pa[t_ids, 0])
        sign = np.where(area[t_ids] * orientation > 0, 1, -1).astype(np.int8)
        nearest = np.rint(t)
        on_centre = np.abs(t - nearest) <= _ON_CENTRE
        floor = np.floor(t)
        marked_a = np.where(on_centre, nearest, np.where(sign > 0, floor + 1, floor)).astype(np.int64)
        valid = (marked_a >= 0) & (marked_a < size[axis])
        index = np.empty((int(valid.sum()), 3))
        index[:, axis], index[:, b], index[:, c] = t[valid], line_b[valid], line_c[valid]
        marked = np.empty((len(index), 3), dtype=np.int64)
        marked[:, axis], marked[:, b], marked[:, c] = marked_a[valid], line_b[valid], line_c[valid]
        outputs.append(
            (np.full(len(index), axis, dtype=np.int8), index, sign[valid], on_centre[valid], marked)
        )
        start = stop
    if not outputs:
        return (
            np.zeros(0, np.int8),
            np.zeros((0, 3)),
            np.zeros(0, np.int8),
            np.zeros(0, bool),
            np.zeros((0, 3), np.int64),
        )
    return tuple(np.concatenate([o[k] for o in outputs]) for k in range(5))


def _mirrors(image: sitk.Image) -> bool:
    return bool(np.linalg.det(index_to_physical_matrix(image)[:3, :3]) < 0)


def barrier_mask(surface: vtk.vtkPolyData, reference: sitk.Image) -> sitk.Image:
    """The resection surface rasterised as a gap-free barrier on a grid.

    A voxel is barrier when, for some crossing of the surface with a segment joining two
    face-neighbour voxel centres, it is the segment's end on the positive side of the
    crossed triangle (or the crossing is its centre). Every such segment then has a
    barrier end, so no face-connected path of non-barrier voxels crosses the surface.

    Parameters
    ----------
    surface : vtkPolyData
        Triangle mesh in the reference's physical space (LPS, mm).
    reference : SimpleITK.Image
        Any 3D grid (origin, spacing, direction honoured).

    Returns
    -------
    SimpleITK.Image of UInt8 (1 on barrier voxels) on the reference grid.
    """
    points, triangles = _as_triangle_mesh(surface)
    size = np.array(reference.GetSize(), dtype=np.int64)
    crossings = surface_crossings(
        physical_to_index(reference, points), triangles, size, flip=_mirrors(reference)
    )
    array = np.zeros(size[::-1], dtype=np.uint8)
    array[crossings.marked[:, 2], crossings.marked[:, 1], crossings.marked[:, 0]] = 1
    mask = sitk.GetImageFromArray(array)
    mask.CopyInformation(reference)
    return mask


class _Grid:
    """Flat-index arithmetic on the cropped working grid (numpy order k, j, i)."""

    def __init__(self, size_ijk) -> None:
        self.size = np.asarray(size_ijk, dtype=np.int64)
        self.strides = np.array([1, self.size[0], self.size[0] * self.size[1]], dtype=np.int64)

    def flat(self, ijk: np.ndarray) -> np.ndarray:
        return ijk @ self.strides

    def coords(self, flat: np.ndarray) -> np.ndarray:
        k, rest = np.divmod(flat, self.strides[2])
        j, i = np.divmod(rest, self.strides[1])
        return np.stack([i, j, k], axis=-1)


def _check_label(liver_label, liver_value) -> None:
    if not isinstance(liver_label, sitk.Image):
        raise InputError(f"liver_label must be a SimpleITK.Image, got {type(liver_label).__name__}")
    if liver_label.GetDimension() != 3 or liver_label.GetNumberOfComponentsPerPixel() != 1:
        raise InputError("liver_label must be a 3D scalar label image")
    if liver_label.GetPixelID() in (sitk.sitkFloat32, sitk.sitkFloat64):
        raise InputError("liver_label holds floating-point values: pass an integer label image (cast it)")
    if not isinstance(liver_value, (int, np.integer)) or liver_value < 1:
        raise InputError(f"liver_value must be a positive integer label, got {liver_value!r}")


def _liver_box(array: np.ndarray, liver_value: int) -> tuple[slice, slice, slice]:
    """Bounding box (numpy k, j, i slices) of the voxels >= liver_value."""
    # Two max-projections of the uint label array: cheaper than a full boolean copy.
    plane = array.max(axis=0) >= liver_value
    if not plane.any():
        raise InputError(
            f"the label image has no parenchyma (no voxel of value {liver_value} or above): "
            "check the label convention (0 background, 1 parenchyma, 2+ tumours)"
        )
    rows, cols = np.flatnonzero(plane.any(axis=1)), np.flatnonzero(plane.any(axis=0))
    y0, y1, x0, x1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
    depth = np.flatnonzero(array[:, y0:y1, x0:x1].max(axis=(1, 2)) >= liver_value)
    return slice(int(depth[0]), int(depth[-1]) + 1), slice(int(y0), int(y1)), slice(int(x0), int(x1))


def _sub_reference(image: sitk.Image, box) -> sitk.Image:
    reference = sitk.Image([s.stop - s.start for s in box[::-1]], sitk.sitkUInt8)
    reference.SetSpacing(image.GetSpacing())
    reference.SetDirection(image.GetDirection())
    reference.SetOrigin(image.TransformIndexToPhysicalPoint([int(s.start) for s in box[::-1]]))
    return reference


def _segment_keys(lower_flat: np.ndarray, axis: np.ndarray) -> np.ndarray:
    return lower_flat * 3 + axis


def _hit_segments(crossings: SurfaceCrossings, grid: _Grid):
    """Keys (lower voxel * 3 + axis) of the segments touched by the surface, and for each
    touched segment the sum of its crossings' signs (0: it grazes, entering and leaving)."""
    axis = crossings.axis.astype(np.int64)
    coordinate = np.floor(crossings.index[np.arange(len(axis)), axis]).astype(np.int64)
    centre = crossings.on_centre
    # A crossing on a centre touches the segments on both sides of that centre.
    lower_a = np.concatenate(
        [
            coordinate[~centre],
            crossings.marked[centre, axis[centre]] - 1,
            crossings.marked[centre, axis[centre]],
        ]
    )
    axes = np.concatenate([axis[~centre], axis[centre], axis[centre]])
    rows = np.concatenate([np.flatnonzero(~centre), np.flatnonzero(centre), np.flatnonzero(centre)])
    lower = crossings.marked[rows].copy()
    lower[np.arange(len(rows)), axes] = lower_a
    inside = (lower_a >= 0) & (lower_a <= grid.size[axes] - 2)
    keys = _segment_keys(grid.flat(lower[inside]), axes[inside])
    signs = np.where(centre[rows[inside]], 0, crossings.sign[rows[inside]]).astype(np.int64)
    unique, inverse = np.unique(keys, return_inverse=True)
    return unique, np.bincount(inverse, weights=signs, minlength=len(unique)).astype(np.int64)


def _is_hit(keys: np.ndarray, hit_keys: np.ndarray) -> np.ndarray:
    position = np.minimum(np.searchsorted(hit_keys, keys), max(len(hit_keys) - 1, 0))
    return hit_keys[position] == keys if len(hit_keys) else np.zeros(len(keys), bool)


def _neighbours(flat: np.ndarray, grid: _Grid, axis: int, step: int):
    """Face neighbours along one axis: (neighbour flat index, in-grid mask, segment key)."""
    coordinate = grid.coords(flat)[:, axis] + step
    valid = (coordinate >= 0) & (coordinate < grid.size[axis])
    neighbour = flat + step * grid.strides[axis]
    lower = np.minimum(flat, neighbour)
    return neighbour, valid, _segment_keys(lower, axis)


def _assign_barrier(
    barrier_flat, on_surface, liver, barrier, grown, grid, hit_keys
) -> tuple[np.ndarray, int]:
    """Side of each barrier voxel: True for resected.

    A barrier voxel lies on the side of the neighbours it reaches by a face step that the
    surface does not cross (its centre and theirs are on the same side). A voxel whose
    centre is on the surface (``on_surface``) has no side: it is resected when it touches
    the resected side (ties never enlarge the remnant). Voxels whose every plain neighbour
    is barrier take the side of their barrier neighbours, layer by layer; voxels with none
    at all take the side opposite to the neighbours across the surface.
    Returns the flags and the number of voxels whose plain neighbours disagree.
    """
    n = len(barrier_flat)
    votes_resected = np.zeros(n, np.int64)
    votes_remnant = np.zeros(n, np.int64)
    across_resected = np.zeros(n, bool)
    across_remnant = np.zeros(n, bool)
    links_from, links_to = [], []
    for axis in range(3):
        for step in (-1, 1):
            neighbour, valid, key = _neighbours(barrier_flat, grid, axis, step)
            neighbour = np.where(valid, neighbour, 0)
            in_liver = valid & liver[neighbour]
            crossed = _is_hit(key, hit_keys)
            plain = in_liver & ~barrier[neighbour]
            votes_resected += plain & ~crossed & grown[neighbour]
            votes_remnant += plain & ~crossed & ~grown[neighbour]
            across_resected |= plain & crossed & grown[neighbour]
            across_remnant |= plain & crossed & ~grown[neighbour]
            link = np.flatnonzero(in_liver & barrier[neighbour] & ~crossed)
            links_from.append(link)
            links_to.append(np.searchsorted(barrier_flat, neighbour[link]))
    resected = votes_resected > votes_remnant
    decided = (votes_resected + votes_remnant) > 0
    conflicts = int(np.sum((votes_resected > 0) & (votes_remnant > 0) & ~on_surface))
    resected[on_surface] = across_resected[on_surface] | (votes_resected[on_surface] > 0)
    decided |= on_surface & (across_resected | across_remnant | decided)
    source, target = np.concatenate(links_from), np.concatenate(links_to)
    for _ in range(64):
        open_links = ~decided[source] & decided[target]
        if not open_links.any():
            break
        total = np.bincount(source[open_links], minlength=n)
        yes = np.bincount(source[open_links], weights=resected[target[open_links]], minlength=n)
        newly = total > 0
        resected[newly] = 2 * yes[newly] > total[newly]
        decided |= newly
    rest = ~decided
    resected[rest] = across_remnant[rest] & ~across_resected[rest]
    return resected, conflicts


def _walk_off_barrier(start, coordinate, grid, axis, step, barrier, hit_keys):
    """From ``start``, step along ``axis`` (at most twice) while on barrier voxels, never
    through a segment the surface touches. Returns the voxel reached and a validity mask."""
    current, valid = start.copy(), np.ones(len(start), bool)
    for _ in range(2):
        on_barrier = valid & barrier[current]
        following = current + step * grid.strides[axis]
        coordinate_next = coordinate + step
        inside = (coordinate_next >= 0) & (coordinate_next < grid.size[axis])
        key = _segment_keys(np.minimum(current, following), axis)
        free = inside & ~_is_hit(np.where(inside, key, 0), hit_keys)
        move = on_barrier & free
        valid &= ~on_barrier | free
        current = np.where(move, following, current)
        coordinate = np.where(move, coordinate_next, coordinate)
    return current, valid & ~barrier[current]


def _leak_crossings(crossings, grid, hit_keys, hit_sums, liver, barrier, grown) -> np.ndarray:
    """Rows of ``crossings`` where the grown region holds voxels on both sides: the nearest
    non-barrier voxel before and after the crossing along its line."""
    rows = np.flatnonzero(~crossings.on_centre)
    leaks = []
    for axis in range(3):
        mine = rows[crossings.axis[rows] == axis]
        lower_a = np.floor(crossings.index[mine, axis]).astype(np.int64)
        inside = (lower_a >= 0) & (lower_a <= grid.size[axis] - 2)
        mine, lower_a = mine[inside], lower_a[inside]
        lower = crossings.marked[mine].copy()
        lower[:, axis] = lower_a
        lower_flat = grid.flat(lower)
        position = np.searchsorted(hit_keys, _segment_keys(lower_flat, axis))
        transversal = hit_sums[np.minimum(position, len(hit_sums) - 1)] != 0
        mine, lower_a, lower_flat = mine[transversal], lower_a[transversal], lower_flat[transversal]
        below, ok_below = _walk_off_barrier(lower_flat, lower_a, grid, axis, -1, barrier, hit_keys)
        above, ok_above = _walk_off_barrier(
            lower_flat + grid.strides[axis], lower_a + 1, grid, axis, 1, barrier, hit_keys
        )
        both = ok_below & ok_above & liver[below] & liver[above] & grown[below] & grown[above]
        leaks.append(mine[both])
    return np.concatenate(leaks)


def _boundary_points(points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    edges = np.sort(triangles[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    unique, counts = np.unique(edges, axis=0, return_counts=True)
    return points[np.unique(unique[counts == 1])]


def _mm(point) -> str:
    return "(" + ", ".join(f"{v:.1f}" for v in point) + ") mm"


def _grow(work: np.ndarray, seed_flat: np.ndarray, grid: _Grid, lower: int, upper: int) -> np.ndarray:
    image = sitk.GetImageFromArray(work)
    seeds = [tuple(int(v) for v in ijk) for ijk in grid.coords(seed_flat)]
    grown = sitk.ConnectedThreshold(
        image,
        seedList=seeds,
        lower=float(lower),
        upper=float(upper),
        replaceValue=1,
        connectivity=sitk.ConnectedThresholdImageFilter.FaceConnectivity,
    )
    return sitk.GetArrayViewFromImage(grown).ravel() > 0


def _seed_voxels(seeds, liver_label, full, offset, grid, liver_value, barrier) -> np.ndarray:
    from .geometry import as_points

    points = as_points(seeds, "seeds")
    index = np.rint(physical_to_index(liver_label, points)).astype(np.int64)
    size = np.array(liver_label.GetSize())
    for point, ijk in zip(points, index):
        if np.any(ijk < 0) or np.any(ijk >= size):
            raise InputError(
                f"seed {_mm(point)} is outside the label image: place it inside the tumour or the part to resect"
            )
        if full[ijk[2], ijk[1], ijk[0]] < liver_value:
            raise InputError(
                f"seed {_mm(point)} is outside the liver (label 0 there): place it in the parenchyma to resect"
            )
    flat = grid.flat(index - offset)
    on_barrier = barrier[flat]
    if on_barrier.any():
        raise InputError(
            f"seed {_mm(points[np.argmax(on_barrier)])} lies on the resection surface: move it into the part to resect"
        )
    return np.unique(flat)


def _tumour_voxels(crop, reference, tumours, liver, liver_value, first_mesh_id) -> np.ndarray:
    """Tumour id per voxel of the crop (0: none): label values above ``liver_value``, then
    ``first_mesh_id + n`` inside the given tumour mesh n (voxel centres inside), in the liver."""
    meshes = [] if tumours is None else [tumours] if isinstance(tumours, vtk.vtkPolyData) else list(tumours)
    dtype = np.uint8 if first_mesh_id + len(meshes) <= 255 else np.uint32
    ids = crop.ravel().astype(dtype, copy=True)
    ids[ids <= liver_value] = 0
    for number, mesh in enumerate(meshes):
        if not isinstance(mesh, vtk.vtkPolyData):
            raise InputError(
                f"tumours[{number}] must be a closed vtkPolyData surface, got {type(mesh).__name__}"
            )
        inside = sitk.GetArrayViewFromImage(label_from_surface(mesh, reference)).ravel() > 0
        ids[inside & liver & (ids == 0)] = first_mesh_id + number
    return ids


def _tumour_name(identifier: int, first_mesh_id: int, liver_value: int) -> str:
    if identifier >= first_mesh_id:
        return f"tumour {identifier - first_mesh_id + 1}"
    return f"tumour {identifier - liver_value} (label {identifier})"


def resection_volumes(liver_label, surface, *, tumours=None, seeds=None, liver_value: int = 1) -> Volumetry:
    """Resected and remnant volumes of the liver cut by a resection surface.

    Parameters
    ----------
    liver_label : SimpleITK.Image
        Integer label image (any origin, spacing, direction): 0 background,
        ``liver_value`` parenchyma, values above it tumours (:mod:`liverplan.case`).
        Values between 1 and ``liver_value - 1`` are not liver.
    surface : vtkPolyData
        The resection surface, a triangle mesh in the image's physical space (LPS, mm).
        It must cut through the parenchyma: its edge outside the liver. Its orientation
        does not matter for the volumes.
    tumours : sequence of vtkPolyData, optional
        Closed tumour surfaces; the liver voxels inside them are tumour too.
    seeds : (n, 3) array_like, optional
        Points (LPS, mm) in the part to resect. Default: the tumour voxels (the growth
        starts from every tumour; no click needed).
    liver_value : int
        Parenchyma label.

    Returns
    -------
    Volumetry

    Raises
    ------
    InputError
        No parenchyma, a surface outside the image, a seed outside the image or the liver
        or on the surface, no tumour and no seed.
    ResectionLeakError
        The growth reached both sides of the surface (it does not cut through the
        parenchyma), or the surface separates no remnant.
    TumourCutError
        The surface passes between two tumour voxels.
    InvalidPlanError
        The surface separates the tumours from each other (default seeds).
    """
    _check_label(liver_label, liver_value)
    points, triangles = _as_triangle_mesh(surface)
    full = sitk.GetArrayViewFromImage(liver_label)
    box = _liver_box(full, liver_value)
    offset = np.array([s.start for s in box[::-1]], dtype=np.int64)
    reference = _sub_reference(liver_label, box)
    crop = np.array(full[box])
    grid = _Grid(reference.GetSize())
    index_points = physical_to_index(liver_label, points)
    image_size = np.array(liver_label.GetSize())
    if np.any(index_points.max(axis=0) < -0.5) or np.any(index_points.min(axis=0) > image_size - 0.5):
        raise InputError(
            "the resection surface lies outside the label image: are the surface and the image in the "
            "same frame (LPS, mm)?"
        )
    crossings = surface_crossings(index_points - offset, triangles, grid.size, flip=_mirrors(liver_label))

    liver = crop.ravel() >= liver_value
    largest_label = int(crop.max())
    first_mesh_id = largest_label + 1
    tumour_ids = _tumour_voxels(crop, reference, tumours, liver, liver_value, first_mesh_id)
    barrier = np.zeros(liver.size, bool)
    barrier[grid.flat(crossings.marked)] = True
    barrier &= liver
    barrier_flat = np.flatnonzero(barrier)
    if len(barrier_flat) == 0:
        raise ResectionLeakError(
            "the resection surface does not pass through the liver: no volume can be separated; "
            "move the surface into the parenchyma"
        )
    hit_keys, hit_sums = _hit_segments(crossings, grid)
    _check_tumour_cut(hit_keys, grid, tumour_ids, first_mesh_id, liver_value, reference)

    barrier_label = largest_label + 1
    work = crop if barrier_label <= np.iinfo(crop.dtype).max else crop.astype(np.uint32)
    work.ravel()[barrier_flat] = barrier_label
    lower, upper = liver_value, barrier_label - 1
    warnings: list[str] = []
    if seeds is not None:
        seed_flat = _seed_voxels(seeds, liver_label, full, offset, grid, liver_value, barrier)
        grown = _grow(work, seed_flat, grid, lower, upper)
        groups = [seed_flat]
    else:
        grown, seed_flat, groups = _grow_from_tumours(work, tumour_ids, barrier, grid, lower, upper)

    on_surface = np.isin(barrier_flat, grid.flat(crossings.marked[crossings.on_centre]))
    resected_barrier, conflicts = _assign_barrier(
        barrier_flat, on_surface, liver, barrier, grown, grid, hit_keys
    )
    leaks = _leak_crossings(crossings, grid, hit_keys, hit_sums, liver, barrier, grown)
    if len(leaks):
        if len(groups) > 1:
            _check_tumours_together(
                work, groups, crossings, grid, hit_keys, hit_sums, liver, barrier, lower, upper
            )
        raise _leak_error(crossings.index[leaks] + offset, liver_label, points, triangles, full, liver_value)

    resected = grown.copy()
    resected[barrier_flat[resected_barrier]] = True
    remnant = liver & ~resected
    total_voxels = int(liver.sum())
    resected_voxels = int(resected.sum())
    remnant_voxels = total_voxels - resected_voxels
    voxel_ml = float(np.prod(liver_label.GetSpacing())) / 1000.0
    if remnant_voxels < _MIN_REMNANT_FRACTION * total_voxels:
        raise ResectionLeakError(
            f"the resected part would be {100.0 * resected_voxels / total_voxels:.1f} % of the liver: the surface "
            "separates no remnant. Check that it cuts through the parenchyma and that the seeds are on the side "
            "to resect"
        )
    if conflicts:
        warnings.append(
            f"{conflicts} barrier voxels touch both sides without the surface between them (the surface edge "
            "passes within a voxel of the parenchyma); they were given to the majority side"
        )
    missing_tumour = (tumour_ids > 0) & ~resected
    if missing_tumour.any():
        names = sorted(
            {_tumour_name(int(i), first_mesh_id, liver_value) for i in np.unique(tumour_ids[missing_tumour])}
        )
        warnings.append(f"{', '.join(names)} lies (partly) in the remnant: it is not resected by this plan")
    remnant_percent = 100.0 * remnant_voxels / total_voxels
    if remnant_percent < 30.0:
        warnings.append(
            f"the remnant is {remnant_percent:.1f} % of the liver: below 30 % (the usual minimum after "
            "chemotherapy, steatosis or cirrhosis; 20-30 % for a healthy liver)"
        )
    for text in warnings:
        log.warning("%s", text)
    return Volumetry(
        resected_ml=resected_voxels * voxel_ml,
        remnant_ml=remnant_voxels * voxel_ml,
        total_ml=total_voxels * voxel_ml,
        tumour_ml=int(np.count_nonzero(tumour_ids)) * voxel_ml,
        remnant_percent=remnant_percent,
        resected_voxels=resected_voxels,
        remnant_voxels=remnant_voxels,
        total_voxels=total_voxels,
        resected_mask=_full_mask(resected, crop.shape, box, liver_label),
        remnant_mask=_full_mask(remnant, crop.shape, box, liver_label),
        seeds_used=index_to_physical(liver_label, grid.coords(seed_flat) + offset),
        barrier_voxels=len(barrier_flat),
        warnings=tuple(warnings),
    )


def _full_mask(flags: np.ndarray, shape, box, image: sitk.Image) -> sitk.Image:
    mask = sitk.Image(image.GetSize(), sitk.sitkUInt8)
    mask.CopyInformation(image)
    # Pasting the crop in place is cheaper than building the full array in numpy.
    mask[box[2], box[1], box[0]] = sitk.GetImageFromArray(flags.reshape(shape).view(np.uint8))
    return mask


def _grow_from_tumours(work, tumour_ids, barrier, grid, lower, upper):
    """Growth from every tumour: one seed per tumour first, then the tumour voxels the
    growth missed (tumour islands not joined through parenchyma)."""
    candidates = (tumour_ids > 0) & ~barrier
    flat = np.flatnonzero(candidates)
    if len(flat) == 0:
        raise InputError(
            "no tumour to start the growth from: the label image has no tumour label (values above the "
            "parenchyma) and no tumours or seeds were given; pass tumours= or seeds= (points in the part to resect)"
        )
    ids = tumour_ids[flat]
    groups, seeds = [], []
    for identifier in np.unique(ids):
        members = flat[ids == identifier]
        centre = grid.coords(members).mean(axis=0)
        seeds.append(members[np.argmin(np.sum((grid.coords(members) - centre) ** 2, axis=1))])
        groups.append(members)
    seed_flat = np.array(seeds, dtype=np.int64)
    grown = _grow(work, seed_flat, grid, lower, upper)
    missed = flat[~grown[flat]]
    if len(missed):
        grown = grown | _grow(work, missed, grid, lower, upper)
        seed_flat = np.concatenate([seed_flat, missed])
    return grown, seed_flat, groups


def _check_tumour_cut(hit_keys, grid, tumour_ids, first_mesh_id, liver_value, reference) -> None:
    lower, axis = np.divmod(hit_keys, 3)
    upper = lower + grid.strides[axis]
    both = (tumour_ids[lower] > 0) & (tumour_ids[upper] > 0)
    if both.any():
        where = np.flatnonzero(both)
        name = _tumour_name(int(tumour_ids[lower[where[0]]]), first_mesh_id, liver_value)
        point = index_to_physical(
            reference, grid.coords(lower[where[len(where) // 2]])[None, :].astype(float)
        )[0]
        raise TumourCutError(
            f"the resection surface passes through {name} (near {_mm(point)}): its margin is negative and the "
            "volumes would be meaningless; move the surface outside the tumour"
        )


def _check_tumours_together(
    work, groups, crossings, grid, hit_keys, hit_sums, liver, barrier, lower, upper
) -> None:
    """When growth from all tumours leaks, tell apart a surface that separates tumours."""
    for members in groups:
        grown = _grow(work, members[:1], grid, lower, upper)
        if len(_leak_crossings(crossings, grid, hit_keys, hit_sums, liver, barrier, grown)):
            return
    raise InvalidPlanError(
        "the resection surface separates the tumours from each other (they lie on both of its sides): "
        "pass seeds= (points on the side to resect) or tumours= with the tumours this surface removes"
    )


def _leak_error(leak_index, liver_label, points, triangles, full, liver_value) -> ResectionLeakError:
    leak_points = index_to_physical(liver_label, leak_index)
    edge = _boundary_points(points, triangles)
    message = (
        "the resection surface does not cut through the parenchyma: the region grown from the part to resect "
        f"reaches both sides of the surface ({len(leak_points)} places, e.g. near {_mm(leak_points[len(leak_points) // 2])})"
    )
    if len(edge):
        index = np.rint(physical_to_index(liver_label, edge)).astype(np.int64)
        size = np.array(liver_label.GetSize())
        inside = np.all((index >= 0) & (index < size), axis=1)
        in_liver = np.zeros(len(edge), bool)
        in_liver[inside] = full[index[inside, 2], index[inside, 1], index[inside, 0]] >= liver_value
        if in_liver.any():
            message += f"; the surface's edge lies inside the liver at {int(in_liver.sum())} vertices, e.g. near {_mm(edge[in_liver][0])}"
    return ResectionLeakError(
        message + ". No volume is reported: extend the surface beyond the liver boundary"
    )
