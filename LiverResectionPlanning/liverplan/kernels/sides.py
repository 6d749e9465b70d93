"""The sides of a scan-converted barrier on a voxel grid (METHOD.md section 5).

From the crossings of :func:`liverplan.kernels.barrier.surface_crossings`, which face
steps between voxel centres the surface touches (segment keys ``lower voxel * 3 + axis``,
kept sorted or as a :class:`SegmentSet`); from those, the side of each barrier voxel
(:func:`assign_sides`: a step the surface does not cross keeps a voxel on its neighbour's
side) and the detection of a growth that reached both sides of the surface
(:func:`leak_crossings`, docs/algorithms.md, "Volumetry"). :class:`VoxelGrid` is the
flat-index arithmetic they share.

Indices are SimpleITK's (i, j, k); flat indices are numpy's C order of (k, j, i) arrays.
"""

from __future__ import annotations

import numpy as np

from .barrier import SurfaceCrossings

__all__ = [
    "barrier_faces",
    "VoxelGrid",
    "BitFlags",
    "SegmentSet",
    "hit_segments",
    "is_touched",
    "neighbours",
    "assign_sides",
    "leak_crossings",
]


class VoxelGrid:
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


class BitFlags:
    """Flags read as one bit of an integer array: ``flags[index]`` is the bool array
    ``values[index] & bit != 0``. Stands for a bool array wherever the side assignment
    only gathers from it (several surfaces' flags in one array)."""

    def __init__(self, values: np.ndarray, bit) -> None:
        self.values, self.bit = values, values.dtype.type(bit)

    def __getitem__(self, index) -> np.ndarray:
        return (self.values[index] & self.bit) != 0


def segment_keys(lower_flat: np.ndarray, axis: np.ndarray) -> np.ndarray:
    return lower_flat * 3 + axis


def hit_segments(crossings: SurfaceCrossings, grid: VoxelGrid, *, per_crossing: bool = False):
    """Keys (lower voxel * 3 + axis) of the segments touched by the surface, and for each
    touched segment the sum of its crossings' signs (0: it grazes, entering and leaving).
    ``per_crossing``: also, per crossing off the voxel centres, the position of its
    segment among the keys (-1: the segment leaves the grid; -1 for the crossings on a
    centre, which touch two segments)."""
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
    keys = segment_keys(grid.flat(lower[inside]), axes[inside])
    signs = np.where(centre[rows[inside]], 0, crossings.sign[rows[inside]]).astype(np.int64)
    unique, inverse = np.unique(keys, return_inverse=True)
    sums = np.bincount(inverse, weights=signs, minlength=len(unique)).astype(np.int64)
    if not per_crossing:
        return unique, sums
    entry = np.flatnonzero(inside)  # the first int((~centre).sum()) entries are the off-centre crossings
    off = entry < int(np.count_nonzero(~centre))
    position = np.full(len(axis), -1, np.int64)
    position[rows[entry[off]]] = inverse[off]
    return unique, sums, position


class SegmentSet:
    """A set of segments (keys ``lower voxel * 3 + axis``) as one bit per axis in a byte
    per voxel of the grid: membership costs one gather, where the sorted keys need a
    binary search per query. Only the bytes of the touched voxels are written (the
    zeroed buffer costs no pass over the grid); ``bits`` lets sets share a scratch buffer
    (:meth:`remove` clears what :meth:`add` set)."""

    def __init__(self, keys: np.ndarray, n_voxels: int, *, bits: np.ndarray | None = None) -> None:
        self.bits = np.zeros(n_voxels, np.uint8) if bits is None else bits
        self.add(keys)

    def add(self, keys: np.ndarray) -> None:
        lower, axis = np.divmod(keys, 3)
        for a in range(3):  # unique keys: no voxel twice per axis
            self.bits[lower[axis == a]] |= np.uint8(1 << a)

    def remove(self, keys: np.ndarray) -> None:
        lower, axis = np.divmod(keys, 3)
        for a in range(3):
            self.bits[lower[axis == a]] &= np.uint8(~(1 << a) & 0xFF)

    def contains(self, keys: np.ndarray) -> np.ndarray:
        lower, axis = np.divmod(keys, 3)
        return ((self.bits[lower] >> axis.astype(np.uint8)) & 1).view(bool)


def is_touched(keys: np.ndarray, hit_keys) -> np.ndarray:
    """Per key: in ``hit_keys`` (sorted unique keys, or a :class:`SegmentSet`)."""
    if isinstance(hit_keys, SegmentSet):
        return hit_keys.contains(keys)
    position = np.minimum(np.searchsorted(hit_keys, keys), max(len(hit_keys) - 1, 0))
    return hit_keys[position] == keys if len(hit_keys) else np.zeros(len(keys), bool)


def neighbours(flat: np.ndarray, grid: VoxelGrid, axis: int, step: int, *, coords: np.ndarray | None = None):
    """Face neighbours along one axis: (neighbour flat index, in-grid mask, segment key).
    ``coords``: ``grid.coords(flat)``, when the caller has it (six calls share it)."""
    coordinate = (grid.coords(flat) if coords is None else coords)[:, axis] + step
    valid = (coordinate >= 0) & (coordinate < grid.size[axis])
    neighbour = flat + step * grid.strides[axis]
    lower = np.minimum(flat, neighbour)
    return neighbour, valid, segment_keys(lower, axis)


def barrier_faces(barrier_flat, grid: VoxelGrid, liver, barrier, touched):
    """The six face steps of the barrier voxels ``barrier_flat`` (sorted flat indices).

    Yields, per step, ``(neighbour, in_liver, crossed, link, link_target)``: each voxel's
    neighbour (0 where outside the grid), whether it is a liver voxel, whether the face
    between them is touched by the surface (``touched``: keys or :class:`SegmentSet`),
    and the links to barrier neighbours across untouched faces (positions in
    ``barrier_flat`` of both ends). The side assignment of one surface and the labelling
    of several resections read the same faces.
    """
    coords = grid.coords(barrier_flat)
    for axis in range(3):
        for step in (-1, 1):
            neighbour, valid, key = neighbours(barrier_flat, grid, axis, step, coords=coords)
            neighbour = np.where(valid, neighbour, 0)
            in_liver = valid & liver[neighbour]
            crossed = is_touched(key, touched)
            link = np.flatnonzero(in_liver & barrier[neighbour] & ~crossed)
            yield neighbour, in_liver, crossed, link, np.searchsorted(barrier_flat, neighbour[link])


def assign_sides(barrier_flat, on_surface, liver, barrier, grown, grid, hit_keys) -> tuple[np.ndarray, int]:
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
    for neighbour, in_liver, crossed, link, target in barrier_faces(barrier_flat, grid, liver, barrier, hit_keys):
        plain = in_liver & ~barrier[neighbour]
        votes_resected += plain & ~crossed & grown[neighbour]
        votes_remnant += plain & ~crossed & ~grown[neighbour]
        across_resected |= plain & crossed & grown[neighbour]
        across_remnant |= plain & crossed & ~grown[neighbour]
        links_from.append(link)
        links_to.append(target)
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


#: Longest run of barrier voxels along a lattice line that the leak check walks through.
_MAX_BARRIER_RUN = 64


def _off_barrier(start, coordinate, grid, axis, step, barrier):
    """From ``start``, step along ``axis`` while on barrier voxels (any number of steps up
    to :data:`_MAX_BARRIER_RUN`). Returns the first non-barrier voxel and a validity mask
    (False when the grid ends first or the run is longer). Each step works on the walks
    still on the barrier only (most runs are a voxel or two long)."""
    current = start.copy()
    valid = np.ones(len(start), bool)
    active = np.flatnonzero(barrier[current])
    position, coordinate = current[active], coordinate[active]
    stride, limit = step * grid.strides[axis], grid.size[axis]
    for _ in range(_MAX_BARRIER_RUN):
        if not len(active):
            break
        coordinate = coordinate + step
        inside = (coordinate >= 0) & (coordinate < limit)
        valid[active[~inside]] = False  # the grid ends first: the walk stays where it was
        active, position, coordinate = active[inside], position[inside] + stride, coordinate[inside]
        current[active] = position
        on = barrier[position]
        active, position, coordinate = active[on], position[on], coordinate[on]
    valid[active] = False  # a longer run
    return current, valid


def _walk_off_barrier(start, coordinate, grid, axis, step, barrier, hit_keys):
    """From ``start``, step along ``axis`` (at most twice) while on barrier voxels, never
    through a segment the surface touches. Returns the voxel reached and a validity mask.

    The labelling of several resections (:func:`liverplan.stages.multivolumetry.multi_resection_volumes`)
    joins the components on both sides of each surface crossing with it."""
    current, valid = start.copy(), np.ones(len(start), bool)
    for _ in range(2):
        on_barrier = valid & barrier[current]
        following = current + step * grid.strides[axis]
        coordinate_next = coordinate + step
        inside = (coordinate_next >= 0) & (coordinate_next < grid.size[axis])
        key = segment_keys(np.minimum(current, following), axis)
        free = inside & ~is_touched(np.where(inside, key, 0), hit_keys)
        move = on_barrier & free
        valid &= ~on_barrier | free
        current = np.where(move, following, current)
        coordinate = np.where(move, coordinate_next, coordinate)
    return current, valid & ~barrier[current]


def leak_crossings(crossings, grid, hit_keys, hit_sums, liver, barrier, grown) -> np.ndarray:
    """Rows of ``crossings`` where the grown region holds voxels on both sides of the surface.

    Along every lattice line, each run of barrier voxels lies between two non-barrier
    voxels ``lo`` and ``hi`` (found by walking through the whole run). The crossings inside
    the run are summed with their signs: a non-zero sum means the straight path
    ``lo -> hi`` through the parenchyma crosses the surface (a fold of the surface, or a
    nearly tangent line, enters and leaves: sum 0). When such ``lo`` and ``hi`` are both
    liver voxels and both grown, the growth reached both sides: every crossing of that run
    is returned. ``hit_keys`` and ``hit_sums`` are accepted for compatibility.

    The check finds every growth across a surface part met an odd number of times along
    a lattice line, whatever the barrier's thickness (up to :data:`_MAX_BARRIER_RUN`
    voxels); a growth round a surface that is everywhere doubled by a reversed sheet
    crosses nothing, mod 2, and is not a leak of that surface.
    """
    leaks = []
    for axis in range(3):
        rows = np.flatnonzero(crossings.axis == axis)
        if len(rows) == 0:
            continue
        t = crossings.index[rows, axis]
        on_centre = crossings.on_centre[rows]
        low = np.where(on_centre, np.rint(t), np.floor(t)).astype(np.int64)
        high = np.where(on_centre, low, low + 1)
        inside = (low >= 0) & (high <= grid.size[axis] - 1)
        rows, low, high = rows[inside], low[inside], high[inside]
        base = crossings.marked[rows].copy()
        base[:, axis] = low
        low_flat = grid.flat(base)
        high_flat = low_flat + (high - low) * grid.strides[axis]
        below, ok_below = _off_barrier(low_flat, low, grid, axis, -1, barrier)
        above, ok_above = _off_barrier(high_flat, high, grid, axis, 1, barrier)
        ok = ok_below & ok_above
        rows, below, above = rows[ok], below[ok], above[ok]
        if len(rows) == 0:
            continue
        # One run per (line, lo): every crossing in it shares lo and hi.
        run, inverse = np.unique(below, return_inverse=True)
        net = np.bincount(inverse, weights=crossings.sign[rows].astype(np.float64), minlength=len(run))
        first = np.zeros(len(run), np.int64)
        first[inverse] = np.arange(len(rows))
        top = above[first]
        both = (net != 0) & liver[run] & liver[top] & grown[run] & grown[top]
        leaks.append(rows[both[inverse]])
    return np.concatenate(leaks) if leaks else np.zeros(0, np.int64)
