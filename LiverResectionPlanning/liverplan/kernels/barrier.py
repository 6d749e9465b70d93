"""The resection surface as a gap-free barrier on a voxel grid (METHOD.md section 5).

The surface's triangles are scan-converted along the three index axes of the grid: every
crossing of a triangle with a segment joining two face-neighbour voxel centres marks one
end of the segment. No face-connected path of unmarked voxels can then pass through the
surface, at any surface orientation and any grid (origin, anisotropic spacing, oblique
direction); the derivation is in docs/algorithms.md, "Volumetry". Which face steps the
crossings touch, the side of each barrier voxel and the detection of a growth that reached
both sides are in :mod:`liverplan.kernels.sides`.

Indices are SimpleITK's (i, j, k); flat indices are numpy's C order of (k, j, i) arrays.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import SimpleITK as sitk
from vtkmodules.vtkCommonDataModel import vtkPolyData

from ..errors import InputError
from .distance import triangle_mesh
from .geometry import index_to_physical_matrix, physical_to_index

__all__ = ["SurfaceCrossings", "surface_crossings", "barrier_mask"]


#: For the scan along index axis a, the two other axes (b, c) in cyclic order, so that the
#: 2D cross product in (b, c) is the a-component of the triangle's normal.
_OTHER_AXES = ((1, 2), (2, 0), (0, 1))
#: Barycentric slack of the inclusive point-in-triangle test (relative to the triangle),
#: far above rounding: a lattice line on a shared edge or vertex is taken by every triangle.
_BARYCENTRIC_SLACK = 1e-9
#: A crossing this close (in voxels) to a voxel centre is on that centre.
_ON_CENTRE = 1e-9
#: Edge (voxels) of the blocks of :func:`occupied_blocks`.
BLOCK = 4
#: Candidate (triangle, lattice line) pairs evaluated at once, to bound memory (and to
#: let the allocator reuse the buffers).
_CHUNK = 200_000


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


def as_triangle_mesh(surface) -> tuple[np.ndarray, np.ndarray]:
    """Points and triangles of the resection surface, checked (see distance.triangle_mesh)."""
    _, points, triangles = triangle_mesh(surface, "the resection surface")
    return points, triangles


def surface_crossings(
    index_points: np.ndarray, triangles: np.ndarray, size, *, flip: bool = False, occupied=None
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
    occupied : (K, J, I) bool ndarray, optional
        Blocks of :data:`BLOCK`^3 voxels holding liver (:func:`occupied_blocks`): scan
        only the triangles :func:`triangles_near` keeps, without a pass of floating-point
        work over the whole mesh; large triangles' lines are taken row by row within their
        projection and their crossings with no liver block near are dropped. Every
        crossing that touches a segment with an end in an occupied block is returned, in
        the order of the scan of the near triangles (large ones by blocks of lines).
    """
    size = np.asarray(size, dtype=np.int64)
    coordinates = np.ascontiguousarray(np.asarray(index_points, dtype=np.float64).T)  # (3, n)
    spans, near = _triangle_codes(coordinates, triangles, size, occupied)
    # A triangle can only cross the lattice lines along axis a if its box holds an integer
    # coordinate along both other axes (spans); most small triangles hold no line.
    two_axes = (spans > 2) & (spans != 4)  # {3, 5, 6, 7}: at least two of the three bits
    useful = np.flatnonzero(two_axes if near is None else two_axes & near)
    # (coordinate, vertex, triangle) of the useful triangles only: every per-triangle
    # quantity below is a contiguous 1D array (reductions over a length-3 axis are
    # several times slower in numpy).
    corners = coordinates[:, triangles[useful].T]
    low = np.minimum(np.minimum(corners[:, 0], corners[:, 1]), corners[:, 2])  # (3, u) triangle boxes
    high = np.maximum(np.maximum(corners[:, 0], corners[:, 1]), corners[:, 2])
    spans = spans[useful]
    summed = None if occupied is None else _derived(occupied, "summed", lambda: _summed_blocks(occupied))
    results = []
    for axis, (b, c) in enumerate(_OTHER_AXES):
        both = (1 << b) | (1 << c)
        kept = np.flatnonzero(((spans & both) == both) & (high[axis] >= -1.0) & (low[axis] <= size[axis]))
        columns = None
        if occupied is not None:
            columns = (_derived(occupied, ("columns", axis), lambda a=axis, b=b, c=c: _block_columns(occupied, a, b, c)), summed)
        results.append(_scan_axis(corners, low, high, kept, axis, b, c, size, -1 if flip else 1, columns))
    return SurfaceCrossings(*(np.concatenate([r[field] for r in results]) for field in range(5)))


#: Bit fields of the per-vertex codes of :func:`_triangle_codes`: 16 bits of the clipped
#: floor per axis, then one bit per axis for "within the slack of an integer", then
#: "in or next to an occupied block".
_FIELD = 16
_ON_INTEGER = 3 * _FIELD
_NEAR_BIT = _ON_INTEGER + 3
#: Triangles per chunk of :func:`_triangle_codes`.
_CODE_CHUNK = 8192


def _triangle_codes(coordinates, triangles, size, occupied):
    """Per triangle: the axes along which its box holds an integer coordinate (bit x of
    ``spans``, with the slack of the exact test), and (when ``occupied`` is given) whether
    :func:`triangles_near` keeps it.

    One int64 code per vertex packs its floor along each axis (clipped to [-2, n + 1]: a
    triangle whose clipped floors agree where the true ones do not lies more than a voxel
    outside the grid along that axis and crosses no segment of it), a flag for a
    coordinate within the slack of an integer, and whether the vertex is in or next to an
    occupied block. A triangle's box holds an integer along x exactly when its vertices'
    floors differ or one lies within the slack of an integer: three gathers of codes and
    a few integer operations per triangle decide it.
    """
    if len(triangles) == 0 or coordinates.shape[1] == 0:
        return np.zeros(len(triangles), np.int64), (None if occupied is None else np.zeros(len(triangles), bool))
    if np.any(size + 4 >= 1 << (_FIELD - 1)):
        raise InputError(
            f"the label grid has {size.max()} voxels along an axis: at most {(1 << (_FIELD - 1)) - 5} are supported"
        )
    # The slack is twice the exact test's (1e-9 x an edge's L1 length in the projection,
    # at most twice the largest box extent, itself at most the whole mesh's extent, plus
    # 1e-12), so no triangle the exact test keeps is dropped, rounding included.
    extent = float((coordinates.max(axis=1) - coordinates.min(axis=1)).max())
    bound = 4e-9 * extent + 2e-11
    floor = np.floor(coordinates)  # (3, n)
    fraction = coordinates - floor  # exact
    on_integer = (fraction <= bound) | (fraction >= 1.0 - bound)
    clipped = np.clip(floor, -2.0, (size + 1)[:, None].astype(np.float64)).astype(np.int64)
    clipped += 2
    clipped <<= np.array([[0], [_FIELD], [2 * _FIELD]], np.int64)
    code = clipped[0] | clipped[1] | clipped[2]
    code |= (on_integer.astype(np.int64) << np.arange(_ON_INTEGER, _ON_INTEGER + 3, dtype=np.int64)[:, None]).sum(axis=0)
    if occupied is not None:
        code |= _vertex_near(coordinates, occupied).astype(np.int64) << _NEAR_BIT
    # Chunks of triangles small enough for the allocator to reuse their buffers (no fresh
    # pages per call) and for the cache to hold them.
    spans = np.empty(len(triangles), np.uint8)
    near = np.empty(len(triangles), bool)
    coarse = np.empty(len(triangles), bool)
    field = (1 << _FIELD) - 1
    fields = np.int64(field | (field << _FIELD) | (field << (2 * _FIELD)))
    above_low = np.int64((field - 1) | ((field - 1) << _FIELD) | ((field - 1) << (2 * _FIELD)))
    half = np.int64(sum(((1 << (_FIELD - 1)) - 1) << (_FIELD * a) for a in range(3)))
    tops = np.int64(sum(1 << (_FIELD - 1 + _FIELD * a) for a in range(3)))
    # Brings bits 0, 16 and 32 to 32, 33 and 34 (the other products land on distinct bits).
    gather = np.int64((1 << 32) | (1 << 17) | (1 << 2))
    for begin in range(0, len(triangles), _CODE_CHUNK):
        rows = triangles[begin : begin + _CODE_CHUNK]
        stop = begin + len(rows)
        first, second, third = code[rows[:, 0]], code[rows[:, 1]], code[rows[:, 2]]
        union = first | second
        union |= third
        np.bitwise_xor(second, first, out=second)
        np.bitwise_xor(third, first, out=third)
        differ = np.bitwise_or(second, third, out=second)
        coarse[begin:stop] = (differ & above_low) != 0
        # A field is non-zero when adding 2^15 - 1 to it sets its top bit (fields < 2^15).
        differ &= fields
        nonzero = differ + half
        nonzero |= differ
        nonzero &= tops
        nonzero >>= _FIELD - 1
        nonzero *= gather
        nonzero >>= 32
        nonzero |= union >> _ON_INTEGER
        nonzero &= 7
        spans[begin:stop] = nonzero
        near[begin:stop] = (union >> _NEAR_BIT) & 1
    if occupied is None:
        return spans, None
    # Larger triangles are kept whatever their vertices (triangles_near): a box more than
    # BLOCK - 2 >= 2 voxels across has floors two or more apart, so the floors' bits above
    # the lowest differ; only those candidates get the exact extent test.
    candidates = np.flatnonzero(coarse & ~near)
    if len(candidates):
        # Nor do the triangles whose vertices all lie beyond the grid on one side along
        # an axis (clipped floors all -2, or all n + 1): they cross no segment of it.
        corner = code[triangles[candidates]]
        union = corner[:, 0] | corner[:, 1] | corner[:, 2]
        common = corner[:, 0] & corner[:, 1] & corner[:, 2]
        beyond = np.zeros(len(candidates), bool)
        for axis in range(3):
            beyond |= ((union >> (_FIELD * axis)) & field) == 0
            beyond |= ((common >> (_FIELD * axis)) & field) == size[axis] + 3
        candidates = candidates[~beyond]
    if len(candidates):
        near[candidates] = _large(coordinates, triangles[candidates], BLOCK)
    return spans, near


def _large(coordinates, triangles, block):
    """Triangles more than ``block - 2`` voxels across along some axis."""
    first, second, third = np.ascontiguousarray(triangles.T)
    large = np.zeros(len(first), bool)
    for axis in range(3):
        c0, c1, c2 = coordinates[axis][first], coordinates[axis][second], coordinates[axis][third]
        large |= np.maximum(np.maximum(c0, c1), c2) - np.minimum(np.minimum(c0, c1), c2) > block - 2
    return large


def _lines(low, high, slack, count):
    """First and last lattice coordinate in [low - slack, high + slack], inside the grid."""
    first, last = np.maximum(np.ceil(low - slack), 0), np.minimum(np.floor(high + slack), count - 1)
    return first.astype(np.int64), last.astype(np.int64)


def _block_columns(occupied, axis, b, c):
    """Running counts of the occupied blocks along ``axis``: (n_a + 1, n_b, n_c) int32
    over the block grid in (axis, b, c) order (a column's count between two block rows is
    a difference)."""
    ordered = occupied.transpose(2 - axis, 2 - b, 2 - c)  # numpy's (k, j, i) -> (a, b, c)
    counts = np.zeros((ordered.shape[0] + 1,) + ordered.shape[1:], np.int32)
    np.cumsum(ordered, axis=0, out=counts[1:])
    return counts


def _summed_blocks(occupied):
    """Summed-area table of the occupied blocks: (K + 1, J + 1, I + 1) int32, the count of
    occupied blocks below each corner (a box's count is a difference of eight)."""
    summed = np.zeros(tuple(n + 1 for n in occupied.shape), np.int32)
    summed[1:, 1:, 1:] = occupied
    for axis in range(3):
        np.cumsum(summed, axis=axis, out=summed)
    return summed


def _occupied_in(summed, low, high):
    """Per box of blocks (``low``, ``high``: (3, n) int block indices (i, j, k), inclusive,
    clipped here): holds an occupied block."""
    ends = [np.clip(low[x], 0, summed.shape[2 - x] - 1) for x in range(3)]
    tops = [np.clip(high[x] + 1, 0, summed.shape[2 - x] - 1) for x in range(3)]
    n_j, n_i = summed.shape[1], summed.shape[2]
    flat = summed.ravel()
    total = np.zeros(len(ends[0]), np.int64)
    for corner in range(8):
        i, j, k = (tops[x] if corner >> x & 1 else ends[x] for x in range(3))
        sign = 1 if bin(corner).count("1") % 2 == 1 else -1
        total += sign * flat[(k * n_j + j) * n_i + i].astype(np.int64)
    return total > 0


def _line_boxes(t_ids, first_b, last_b, min_a, max_a, low_c, high_c, axis, b, c):
    """Boxes of blocks (for :func:`_occupied_in`) around lines ``first_b..last_b`` of
    triangles ``t_ids``: their lines along c, and 2 voxels beyond their extent along a."""
    low, high = np.empty((3, len(t_ids)), np.int64), np.empty((3, len(t_ids)), np.int64)
    low[axis] = np.floor((min_a[t_ids] - 2.0) * (1.0 / BLOCK))
    high[axis] = np.floor((max_a[t_ids] + 2.0) * (1.0 / BLOCK))
    low[b], high[b] = first_b // BLOCK, last_b // BLOCK
    low[c], high[c] = low_c[t_ids] // BLOCK, high_c[t_ids] // BLOCK
    return low, high


def _near_liver(columns, low_a, high_a, block_b, block_c):
    """Per (triangle or crossing, block of lattice lines) pair: an occupied block in that
    column within 2 voxels, along the lines, of the extent ``[low_a, high_a]``. A
    crossing there touches segments with ends within 1.5 voxels of it: the lines of the
    other pairs touch no liver segment."""
    n_a, n_c = columns.shape[0] - 1, columns.shape[2]
    first = np.clip(np.floor((low_a - 2.0) * (1.0 / BLOCK)), 0, n_a).astype(np.int64)
    last = np.clip(np.floor((high_a + 2.0) * (1.0 / BLOCK)) + 1, 0, n_a).astype(np.int64)
    column = block_b * n_c + block_c
    flat = columns.reshape(n_a + 1, -1)
    return flat[last, column] > flat[first, column]


def _enumerate(counts):
    """For items with ``counts`` each: (item of each slot, rank of the slot in its item)."""
    item = np.repeat(np.arange(len(counts)), counts)
    rank = np.arange(len(item)) - np.repeat(np.cumsum(counts) - counts, counts)
    return item, rank


#: A triangle spanning more lattice lines than this along an axis has its lines taken
#: row by row, within its projection (large triangles, a skirt's, are often slivers in
#: projection: their boxes hold many lines they do not cover).
_MANY_LINES = BLOCK * BLOCK
#: Half-width (voxels) of the band around a row of lines whose part of a triangle gives
#: the row's candidate lines, and their margin: far above the exact test's slack (at most
#: 1e-9 of the triangle's extent) and its rounding, so no line it keeps is left out.
_ROW_MARGIN = 1e-3


def _row_extents(pb, pc, line_b):
    """Per (triangle, row) item: the extent along c of the triangle's part within the band
    ``|b - line_b| <= _ROW_MARGIN``, grown by the margin (``pb``, ``pc``: (3, items)
    vertex coordinates). The part is a convex polygon whose extreme points lie on the
    triangle's edges within the band: each edge's clipped stretch gives two of them."""
    low = np.full(len(line_b), np.inf)
    high = np.full(len(line_b), -np.inf)
    below, above = line_b - _ROW_MARGIN, line_b + _ROW_MARGIN
    with np.errstate(divide="ignore", invalid="ignore"):
        for u, v in ((0, 1), (1, 2), (2, 0)):
            b0, b1, c0, c1 = pb[u], pb[v], pc[u], pc[v]
            meets = (np.maximum(b0, b1) >= below) & (np.minimum(b0, b1) <= above)
            step = b1 - b0
            flat = step == 0
            t_below = np.where(flat, 0.0, np.clip((below - b0) / step, 0.0, 1.0))
            t_above = np.where(flat, 1.0, np.clip((above - b0) / step, 0.0, 1.0))
            first, second = c0 + t_below * (c1 - c0), c0 + t_above * (c1 - c0)
            low = np.where(meets, np.minimum(low, np.minimum(first, second)), low)
            high = np.where(meets, np.maximum(high, np.maximum(first, second)), high)
    # Every row lies within the slack of the triangle's box, so some edge meets its band;
    # should none, the row keeps all its lines.
    none = low > high
    low[none], high[none] = -np.inf, np.inf
    return low - _ROW_MARGIN, high + _ROW_MARGIN


def _crossings_of(geometry, t_ids, line_b, line_c, columns=None):
    """The crossings of (triangle, lattice line) pairs: barycentric test and interpolation.

    ``columns`` (:func:`_block_columns`): keep only the crossings whose lines' block has
    liver within 2 voxels of them (:func:`_near_liver`), those that can touch a liver
    segment. Returns the five fields of :class:`SurfaceCrossings` for the kept pairs and
    their triangles."""
    pa, pb, pc, e1b, e1c, e2b, e2c, area, min_a, max_a, axis, b, c, size, orientation = geometry
    qb = line_b - pb[0, t_ids]
    qc = line_c - pc[0, t_ids]
    inv = 1.0 / area[t_ids]
    l1 = (qb * e2c[t_ids] - qc * e2b[t_ids]) * inv
    l2 = (e1b[t_ids] * qc - e1c[t_ids] * qb) * inv
    inside = (l1 >= -_BARYCENTRIC_SLACK) & (l2 >= -_BARYCENTRIC_SLACK) & (l1 + l2 <= 1.0 + _BARYCENTRIC_SLACK)
    t_ids, line_b, line_c, l1, l2 = t_ids[inside], line_b[inside], line_c[inside], l1[inside], l2[inside]
    a0 = pa[0, t_ids]
    t = a0 + l1 * (pa[1, t_ids] - a0) + l2 * (pa[2, t_ids] - a0)
    if columns is not None:
        # Within the triangle's extent, as the block test of whole triangles reads it.
        at = np.clip(t, min_a[t_ids], max_a[t_ids])
        close = _near_liver(columns, at, at, line_b // BLOCK, line_c // BLOCK)
        t_ids, line_b, line_c, t = t_ids[close], line_b[close], line_c[close], t[close]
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
    fields = (np.full(len(index), axis, dtype=np.int8), index, sign[valid], on_centre[valid], marked)
    return fields, t_ids[valid]


def _scan_axis(corners, low, high, kept, axis, b, c, size, orientation, columns=None):
    pa, pb, pc = corners[axis][:, kept], corners[b][:, kept], corners[c][:, kept]  # (3 vertices, kept)
    min_b, max_b, min_c, max_c = low[b, kept], high[b, kept], low[c, kept], high[c, kept]
    min_a, max_a = low[axis, kept], high[axis, kept]
    e1b, e1c = pb[1] - pb[0], pc[1] - pc[0]
    e2b, e2c = pb[2] - pb[0], pc[2] - pc[0]
    area = e1b * e2c - e1c * e2b
    scale = np.maximum(np.abs(e1b) + np.abs(e1c), np.abs(e2b) + np.abs(e2c))
    slack = 1e-9 * scale + 1e-12
    low_b, high_b = _lines(min_b, max_b, slack, size[b])
    low_c, high_c = _lines(min_c, max_c, slack, size[c])
    useful = (np.abs(area) > 1e-14 * scale**2) & (high_b >= low_b) & (high_c >= low_c)
    kept = np.flatnonzero(useful)
    count_c = high_c[kept] - low_c[kept] + 1
    counts = (high_b[kept] - low_b[kept] + 1) * count_c
    geometry = (pa, pb, pc, e1b, e1c, e2b, e2c, area, min_a, max_a, axis, b, c, size, orientation)
    outputs = []

    if columns is not None:
        columns, summed = columns
        many = counts > _MANY_LINES
        big, kept, count_c, counts = kept[many], kept[~many], count_c[~many], counts[~many]
        if len(big):
            # Row by row: each row's lines within the triangle's projection (grown by a
            # margin), then the exact test and the liver test of each crossing.
            # Triangles, then rows, with no liver block within 2 voxels of their box along
            # the lines (most of a skirt's): none of their crossings can touch a liver segment.
            big = big[_occupied_in(summed, *_line_boxes(big, low_b[big], high_b[big], min_a, max_a, low_c, high_c, axis, b, c))]
            item, rank = _enumerate(high_b[big] - low_b[big] + 1)
            t_ids = big[item]
            line_b = low_b[t_ids] + rank
            close = _occupied_in(summed, *_line_boxes(t_ids, line_b, line_b, min_a, max_a, low_c, high_c, axis, b, c))
            t_ids, line_b = t_ids[close], line_b[close]
            c_low, c_high = _row_extents(pb[:, t_ids], pc[:, t_ids], line_b.astype(np.float64))
            first_c = np.maximum(np.ceil(np.clip(c_low, -1.0, size[c])), low_c[t_ids]).astype(np.int64)
            last_c = np.minimum(np.floor(np.clip(c_high, -1.0, size[c])), high_c[t_ids]).astype(np.int64)
            item, rank = _enumerate(np.maximum(last_c - first_c + 1, 0))
            fields, owner = _crossings_of(geometry, t_ids[item], line_b[item], first_c[item] + rank, columns)
            # In the order of a scan by blocks of BLOCK x BLOCK lines (triangle, block row,
            # block column, line row, line): what a leak message names does not depend
            # on the enumeration.
            row, line = fields[4][:, b], fields[4][:, c]
            order = np.lexsort((line, row, line // BLOCK, row // BLOCK, owner))
            outputs.append(tuple(field[order] for field in fields))
    ends = np.cumsum(counts)
    start = 0
    while start < len(kept):
        # Chunks of whole triangles holding about _CHUNK candidate lines.
        base = ends[start - 1] if start else 0
        stop = max(start + 1, int(np.searchsorted(ends, base + _CHUNK, side="right")))
        chunk = kept[start:stop]
        tri, offset = _enumerate(counts[start:stop])
        nc = count_c[start:stop][tri]
        t_ids = chunk[tri]
        outputs.append(_crossings_of(geometry, t_ids, low_b[t_ids] + offset // nc, low_c[t_ids] + offset % nc)[0])
        start = stop
    if not outputs:
        return np.zeros(0, np.int8), np.zeros((0, 3)), np.zeros(0, np.int8), np.zeros(0, bool), np.zeros((0, 3), np.int64)
    return tuple(np.concatenate([o[k] for o in outputs]) for k in range(5))


def to_index(image: sitk.Image, points: np.ndarray) -> np.ndarray:
    """Physical points (LPS, mm) -> continuous (i, j, k) indices of the image's grid.

    As :func:`liverplan.kernels.geometry.physical_to_index`, but one (n, 3) x (3, 3) product with
    the inverse matrix rather than a solve with n right-hand sides (0.4 ms against 6 ms
    for 40,000 points).
    """
    matrix = index_to_physical_matrix(image)
    return (np.asarray(points, dtype=np.float64) - matrix[:3, 3]) @ np.linalg.inv(matrix[:3, :3]).T


def occupied_blocks(values: np.ndarray, lowest: int, block: int = BLOCK) -> np.ndarray:
    """(K, J, I) bool: the blocks of ``block``^3 voxels of a (k, j, i) array holding a
    value >= ``lowest`` (the last block along an axis may be partial)."""
    reduced = values
    for axis in range(3):  # the slowest axis first: maxima of whole planes, then of 1/4 of the data
        reduced = _block_max(reduced, axis, block)
    return reduced >= lowest


def _block_max(values: np.ndarray, axis: int, block: int) -> np.ndarray:
    count = values.shape[axis]
    whole = count // block * block
    head = values[(slice(None),) * axis + (slice(0, whole),)]
    shape = values.shape[:axis] + (count // block, block) + values.shape[axis + 1 :]
    grouped = head.reshape(shape)
    within = (slice(None),) * (axis + 1)
    maximum = grouped[within + (0,)]
    for offset in range(1, block):  # elementwise maxima: a .max over a short inner axis is slow
        maximum = np.maximum(maximum, grouped[within + (offset,)])
    parts = [maximum]
    if whole < count:
        parts.append(values[(slice(None),) * axis + (slice(whole, count),)].max(axis=axis, keepdims=True))
    return np.concatenate(parts, axis=axis)


def triangles_near(index_points: np.ndarray, triangles: np.ndarray, occupied: np.ndarray, block: int = BLOCK):
    """Rows of ``triangles`` that can touch a segment with an end in an occupied block.

    A crossing lies in its triangle's box and touches segments whose ends are within 1.5
    voxels of it along the segment's axis (a crossing on a centre touches the segments on
    both sides of that centre), so only the voxels of the triangle's box grown by 2 can
    be segment ends. A triangle at most ``block - 2`` voxels across has that grown box
    within one block of each of its vertices' blocks: it is kept when a vertex lies in or
    next to an occupied block. Larger triangles are kept. Every segment with an end in an
    occupied block thus keeps all its crossings, and the scan conversion of the kept
    triangles is exact there (work grows with the surface near the liver, not the mesh).
    """
    coordinates = np.ascontiguousarray(np.asarray(index_points, dtype=np.float64).T)  # (3, n): 1D arrays per axis
    vertex_near = _vertex_near(coordinates, occupied, block)
    first, second, third = np.ascontiguousarray(triangles.T)
    keep = vertex_near[first] | vertex_near[second] | vertex_near[third]
    return np.flatnonzero(keep | _large(coordinates, triangles, block))


#: The last read-only occupancy (the surfaces of one call, or the calls on one shared case
#: labelmap, use the same array) and what was derived from it: its dilation, its running
#: counts per axis, its summed-area table.
_last_occupancy: list = [None, {}]


def _derived(occupied: np.ndarray, name, make):
    """``make()``, kept with ``occupied`` while it is the last read-only occupancy."""
    if occupied.flags.writeable:
        return make()
    if _last_occupancy[0] is not occupied:
        _last_occupancy[:] = [occupied, {}]  # holds the array: its id is not reused meanwhile
    cache = _last_occupancy[1]
    if name not in cache:
        cache[name] = make()
    return cache[name]


def _vertex_near(coordinates: np.ndarray, occupied: np.ndarray, block: int = BLOCK) -> np.ndarray:
    """Per vertex ((3, n) index coordinates): in or next to an occupied block."""
    from scipy import ndimage

    # Blocks in or next to an occupied one, with a border of one block around the grid.
    near = _derived(
        occupied, ("dilation", block), lambda: ndimage.binary_dilation(np.pad(occupied, 1), np.ones((3, 3, 3), bool))
    )
    n_k, n_j, n_i = near.shape
    cell = np.floor(coordinates * (1.0 / block)).astype(np.int64) + 1
    for axis, count in enumerate((n_i, n_j, n_k)):
        np.clip(cell[axis], 0, count - 1, out=cell[axis])  # far vertices: a border block
    return near.ravel()[(cell[2] * n_j + cell[1]) * n_i + cell[0]]


def mirrors(image: sitk.Image) -> bool:
    return bool(np.linalg.det(index_to_physical_matrix(image)[:3, :3]) < 0)


def barrier_mask(surface: vtkPolyData, reference: sitk.Image) -> sitk.Image:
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
    points, triangles = as_triangle_mesh(surface)
    size = np.array(reference.GetSize(), dtype=np.int64)
    crossings = surface_crossings(
        physical_to_index(reference, points), triangles, size, flip=mirrors(reference)
    )
    array = np.zeros(size[::-1], dtype=np.uint8)
    array[crossings.marked[:, 2], crossings.marked[:, 1], crossings.marked[:, 0]] = 1
    mask = sitk.GetImageFromArray(array)
    mask.CopyInformation(reference)
    return mask
