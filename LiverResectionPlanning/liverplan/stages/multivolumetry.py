"""Volumes of several resections at once (METHOD.md section 5, issue 12).

Every resection surface is a barrier in one labelling of the liver: the components of the
liver minus all barriers, and the graph of which components meet across which surface,
give each voxel the set of resections that remove it (:class:`MultiVolumetry`,
:func:`multi_resection_volumes`; docs/algorithms.md, "Several resections at once"). Each
surface is scan-converted and its barrier voxels given their side as in the one-surface
volumetry (:mod:`liverplan.stages.volumetry`), whose result this one extends.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import SimpleITK as sitk

from ..errors import InputError, InvalidPlanError, ResectionLeakError
from ..kernels.barrier import as_triangle_mesh, mirrors, occupied_blocks, surface_crossings, to_index
from ..kernels.geometry import index_to_physical
from ..kernels.sides import BitFlags, SegmentSet, VoxelGrid, assign_sides, hit_segments, is_touched
from .extension import extend_edges
from .labelmaps import _cached_liver_box, _check_label, _sub_reference, _tumour_voxels
from .volumetry import _MIN_REMNANT_FRACTION, Volumetry, _mm, _result, _tumour_cut, _tumour_name

__all__ = ["MultiVolumetry", "multi_resection_volumes", "MAX_RESECTIONS"]

log = logging.getLogger(__name__)


#: At most this many resections in one plan (the voxel memberships are bits of a uint32).
MAX_RESECTIONS = 16


@dataclass(frozen=True)
class MultiVolumetry(Volumetry):
    """Volumes of a plan with several resection surfaces, all barriers in one labelling.

    The inherited fields are the combined result (``resected_*``: the union of the
    resections, overlaps counted once; ``resected_voxels + remnant_voxels ==
    total_voxels`` exactly). Resection ``r`` is the part of the liver on the resected side
    of surface ``r`` (the side holding its tumours), whatever the other surfaces do.

    Attributes
    ----------
    resection_voxels, resection_ml : tuple, one per resection
        What each resection removes (a voxel in two resections counts in both).
    exclusive_voxels : tuple of int, one per resection
        Voxels removed by that resection only.
    overlap_voxels, overlap_ml :
        Voxels removed by two resections or more (counted once in ``resected_*``).
    membership : (k, j, i) uint16 ndarray
        Bit r set where resection r removes the voxel, on the liver's bounding box ``box``
        (numpy slices) of the label grid; :attr:`resection_label` and
        :meth:`resection_mask` make images of it.
    tumour_resections : tuple of (int or None), one per tumour
        The resection holding most of the tumour's voxels (None: none holds any).
    findings : tuple of str
        What makes the plan invalid: a resection that removes nothing (or nothing that
        another does not), a tumour (partly) left in the remnant, a surface through a
        tumour. Empty for a valid plan.
    """

    resection_voxels: tuple = ()
    resection_ml: tuple = ()
    exclusive_voxels: tuple = ()
    overlap_voxels: int = 0
    overlap_ml: float = 0.0
    membership: np.ndarray | None = None
    box: tuple = ()
    tumour_resections: tuple = ()
    findings: tuple = ()

    def volumes(self) -> dict:
        """:meth:`Volumetry.volumes` of the combined result, with the overlap (ml)."""
        return {**super().volumes(), "overlap_ml": float(self.overlap_ml)}

    @property
    def resection_label(self) -> sitk.Image:
        """UInt8 on the label grid: 0 not resected, ``r + 1`` for the first resection (lowest
        index) that removes the voxel."""
        bits = self.membership.astype(np.uint32)
        lowest = np.zeros(bits.shape, np.uint8)
        for number in range(len(self.resection_voxels) - 1, -1, -1):
            lowest[((bits >> np.uint32(number)) & 1) == 1] = number + 1
        return self._paste(lowest)

    def resection_mask(self, number: int) -> sitk.Image:
        """UInt8 mask (1 inside) of resection ``number`` (0-based) on the label grid."""
        return self._paste(((self.membership >> np.uint16(number)) & 1).astype(np.uint8))

    @property
    def resection_masks(self) -> tuple[sitk.Image, ...]:
        return tuple(self.resection_mask(r) for r in range(len(self.resection_voxels)))

    def _paste(self, crop: np.ndarray) -> sitk.Image:
        image = sitk.Image(self.resected_mask.GetSize(), sitk.sitkUInt8)
        image.CopyInformation(self.resected_mask)
        image[self.box[2], self.box[1], self.box[0]] = sitk.GetImageFromArray(crop)
        return image


def multi_resection_volumes(
    liver_label, surfaces, *, targets, tumours=None, liver_value: int = 1, edge_extension_mm: float = 0.0
) -> MultiVolumetry:
    """Volumes of the liver cut by several resection surfaces at once.

    Every surface is rasterised as a gap-free barrier (:func:`surface_crossings`, as in
    :func:`resection_volumes`); the liver minus all barriers is labelled once into
    face-connected components. Two components met on either side of a crossing of surface
    ``s`` lie on opposite sides of ``s`` and on the same side of every other surface, so
    the side of every component with respect to each surface follows from the component
    graph (from the components holding the resection's tumours); a component met on both
    sides of a surface means that surface does not separate the liver. Barrier voxels
    take the component of their neighbours not across any surface (docs/algorithms.md).

    Parameters
    ----------
    liver_label : SimpleITK.Image
        As :func:`resection_volumes` (0 background, ``liver_value`` parenchyma, values
        above it tumours; value ``liver_value + 1 + i`` is tumour i).
    surfaces : sequence of vtkPolyData
        One triangle mesh per resection (LPS, mm); at most :data:`MAX_RESECTIONS`.
    targets : sequence of sequence of int
        For each resection, the (0-based) indices of the tumours it removes (its seeds).
    tumours : sequence of vtkPolyData, optional
        Closed tumour surfaces (tumour i); the liver voxels inside them are tumour too.
    liver_value, edge_extension_mm :
        As :func:`resection_volumes`.

    Returns
    -------
    MultiVolumetry

    Raises
    ------
    InputError
        Bad arguments, a surface outside the image, a target tumour with no voxel.
    ResectionLeakError
        A surface does not separate the liver (named), or the remnant is below 1 %.
    InvalidPlanError
        A surface separates the tumours of its own resection.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    from ..kernels.sides import _walk_off_barrier as walk_off_barrier
    from ..kernels.sides import barrier_faces

    _check_label(liver_label, liver_value)
    surfaces = list(surfaces)
    targets = [tuple(int(t) for t in group) for group in targets]
    if not 1 <= len(surfaces) <= MAX_RESECTIONS or len(targets) != len(surfaces):
        raise InputError(
            f"give 1 to {MAX_RESECTIONS} surfaces and one target group per surface, got "
            f"{len(surfaces)} surfaces and {len(targets)} groups"
        )
    full = sitk.GetArrayViewFromImage(liver_label)
    box = _cached_liver_box(liver_label, full, liver_value)
    offset = np.array([s.start for s in box[::-1]], dtype=np.int64)
    reference = _sub_reference(liver_label, box)
    crop = np.array(full[box])
    grid = VoxelGrid(reference.GetSize())
    liver = crop.ravel() >= liver_value
    first_mesh_id = int(crop.max()) + 1
    tumour_ids = _tumour_voxels(crop, reference, tumours, liver, liver_value, first_mesh_id, liver_label, box)
    # Tumour index per voxel (-1: none): label value liver_value + 1 + i, or mesh i.
    tumour_flat = np.flatnonzero(tumour_ids)
    values = tumour_ids[tumour_flat].astype(np.int64)
    tumour_of = np.where(values >= first_mesh_id, values - first_mesh_id, values - liver_value - 1)
    n_tumours = int(tumour_of.max(initial=-1)) + 1
    crossings, keys, sums, positions = [], [], [], []
    barrier = np.zeros(liver.size, bool)
    occupied = occupied_blocks(crop, liver_value)
    occupied.setflags(write=False)  # one dilation for every surface (barrier._vertex_near)
    for number, surface in enumerate(surfaces):
        points, triangles = extend_edges(*as_triangle_mesh(surface), float(edge_extension_mm))
        coordinates = np.ascontiguousarray(to_index(liver_label, points).T)  # (3, n), as resection_volumes
        if np.any(coordinates.max(axis=1) < -0.5) or np.any(coordinates.min(axis=1) > np.array(liver_label.GetSize()) - 0.5):
            raise InputError(f"the surface of resection {number + 1} lies outside the label image (frame LPS, mm?)")
        coordinates -= offset[:, None]
        index_points = coordinates.T
        # Only the triangles near the liver can touch a segment with a liver end (as resection_volumes).
        found = surface_crossings(index_points, triangles, grid.size, flip=mirrors(liver_label), occupied=occupied)
        crossings.append(found)
        hit_keys, hit_sums, position = hit_segments(found, grid, per_crossing=True)
        keys.append(hit_keys)
        sums.append(hit_sums)
        positions.append(position)
        barrier[grid.flat(found.marked)] = True
    barrier &= liver
    all_keys, touch_count = np.unique(np.concatenate(keys), return_counts=True)
    touched = SegmentSet(all_keys, liver.size)
    free = liver & ~barrier
    labelled = sitk.ConnectedComponent(sitk.GetImageFromArray(free.reshape(crop.shape).view(np.uint8)), False)
    component = sitk.GetArrayViewFromImage(labelled).ravel()  # uint32, read-only; labelled lives on
    n_nodes = int(component.max()) + 1

    # Component graph: (a, b, surface) for each transversal crossing touched by one surface only.
    edges = []
    # Segments touched by two surfaces or more: few (where surfaces meet), so a binary search.
    shared_keys = all_keys[touch_count > 1]
    for number, found in enumerate(crossings):
        for axis in range(3):
            # The crossings off the centres, inside the grid (hit_segments' positions).
            position = positions[number][found.axis == axis]
            position = position[position >= 0]
            key = keys[number][position]
            keep = (sums[number][position] != 0) & ~is_touched(key, shared_keys)
            lower_flat = key[keep] // 3
            lower_a = grid.coords(lower_flat)[:, axis]
            below, ok_below = walk_off_barrier(lower_flat, lower_a, grid, axis, -1, barrier, touched)
            above, ok_above = walk_off_barrier(lower_flat + grid.strides[axis], lower_a + 1, grid, axis, 1, barrier, touched)
            ok = ok_below & ok_above & liver[below] & liver[above]
            pair = component[below[ok]].astype(np.int64) * n_nodes + component[above[ok]]
            edges.append(pair * len(surfaces) + number)
    code = np.unique(np.concatenate(edges))
    edges = np.stack([code // len(surfaces) // n_nodes, code // len(surfaces) % n_nodes, code % len(surfaces)], 1)

    # Seeds: per target tumour, the component of its free voxel nearest to its centroid.
    free_tumour = free[tumour_flat]
    seed_flat, bits = [], np.zeros(n_nodes, np.uint32)
    findings: list[str] = []
    for number, group in enumerate(targets):
        if len(keys[number]) == 0 or not barrier[grid.flat(crossings[number].marked)].any():
            findings.append(f"resection {number + 1} removes nothing: its surface does not pass through the liver")
            continue
        seeds = []
        for tumour in group:
            members = tumour_flat[(tumour_of == tumour) & free_tumour]
            if len(members) == 0:
                raise InputError(
                    f"resection {number + 1}: tumour {tumour + 1} has no voxel in the liver off the surfaces "
                    f"(the case has {n_tumours} tumour(s), numbered from 1)"
                )
            coords = grid.coords(members)
            seeds.append(members[np.argmin(np.sum((coords - coords.mean(axis=0)) ** 2, axis=1))])
        seed_flat.extend(seeds)
        bits |= _resection_side(edges, number, component[seeds], n_nodes, connected_components, coo_matrix) << np.uint32(number)

    # Barrier voxels: the component of their face neighbours not across any surface.
    barrier_flat = np.flatnonzero(barrier)
    chosen = np.zeros(len(barrier_flat), np.int64)
    votes, across = [], []
    links_from, links_to = [], []
    for neighbour, in_liver, crossed, link, target in barrier_faces(barrier_flat, grid, liver, barrier, touched):
        plain = in_liver & free[neighbour]
        votes.append(np.flatnonzero(plain & ~crossed) * n_nodes + component[neighbour[plain & ~crossed]])
        across.append(np.stack([np.flatnonzero(plain & crossed), component[neighbour[plain & crossed]]], 1))
        links_from.append(link)
        links_to.append(target)
    # Majority of the plain neighbours; a tie goes to the side of fewer resections, except
    # for voxels whose centre is on a surface (as assign_sides: ties never enlarge the remnant there).
    on_surface = np.zeros(liver.size, bool)
    for found in crossings:
        on_surface[grid.flat(found.marked[found.on_centre])] = True
    code, counts = np.unique(np.concatenate(votes), return_counts=True)
    pairs = np.stack([code // n_nodes, code % n_nodes], 1)
    lean = np.where(on_surface[barrier_flat[pairs[:, 0]]], -1, 1) * _popcount(bits[pairs[:, 1]])
    order = np.lexsort((lean, -counts, pairs[:, 0]))
    first = order[np.r_[True, pairs[order[1:], 0] != pairs[order[:-1], 0]]] if len(order) else order
    chosen[pairs[first, 0]] = pairs[first, 1]
    source, target = np.concatenate(links_from), np.concatenate(links_to)
    for _ in range(64):  # voxels inside the barrier take their barrier neighbours' component
        open_links = (chosen[source] == 0) & (chosen[target] > 0)
        if not open_links.any():
            break
        chosen[source[open_links]] = chosen[target[open_links]]
    rest = np.concatenate(across)
    rest = rest[chosen[rest[:, 0]] == 0]
    if len(rest):  # only neighbours across a surface: ties never enlarge the remnant
        rest = rest[np.lexsort((-_popcount(bits[rest[:, 1]]), rest[:, 0]))]
        head = np.r_[True, rest[1:, 0] != rest[:-1, 0]]
        chosen[rest[head, 0]] = rest[head, 1]
    bits[0] = 0
    voxel_bits = bits.astype(np.uint16)[component]  # 0 outside the free liver
    voxel_bits[barrier_flat] = bits[chosen]
    # A surface's own barrier voxels take their side of it as in resection_volumes
    # (assign_sides), with the other surfaces' voxels as plain neighbours on their side.
    conflicts = 0
    # Per voxel, the surfaces whose barrier it is (a bit each): assign_sides reads one
    # surface's voxels, and the growth's side of it, as one bit of an array (BitFlags),
    # not flags scattered into and cleared from full-size scratch arrays per surface.
    own_bits = np.zeros(liver.size, np.uint16)
    for number, found in enumerate(crossings):
        marked = grid.flat(found.marked)
        own_bits[marked[barrier[marked]]] |= np.uint16(1 << number)
    scratch = np.zeros(liver.size, np.uint8)
    for number, found in enumerate(crossings):
        flag = np.uint16(1 << number)
        own = barrier_flat[(own_bits[barrier_flat] & flag) != 0]  # sorted and unique, as barrier_flat
        if not len(own):
            continue
        on_centre = np.isin(own, grid.flat(found.marked[found.on_centre]))
        own_keys = SegmentSet(keys[number], liver.size, bits=scratch)
        sides, disagree = assign_sides(
            own, on_centre, liver, BitFlags(own_bits, flag), BitFlags(voxel_bits, flag), grid, own_keys
        )
        own_keys.remove(keys[number])
        voxel_bits[own] = np.where(sides, voxel_bits[own] | flag, voxel_bits[own] & ~flag)
        conflicts += disagree

    voxel_ml = float(np.prod(liver_label.GetSpacing())) / 1000.0
    total_voxels = int(np.count_nonzero(liver))
    # Counts over the resected voxels only (a bincount of the whole box casts it to int64).
    removed = np.flatnonzero(voxel_bits)
    counts = np.bincount(voxel_bits[removed], minlength=1 << len(surfaces))
    counts[0] = total_voxels - len(removed)
    values = np.arange(len(counts), dtype=np.uint32)
    member = (values[:, None] >> np.arange(len(surfaces), dtype=np.uint32)) & 1  # (values, resections)
    per_resection = counts @ member
    exclusive = tuple(int(counts[1 << r]) for r in range(len(surfaces)))
    resected_voxels = total_voxels - int(counts[0])
    remnant_voxels = int(counts[0])
    overlap_voxels = int(counts[_popcount(values) >= 2].sum())
    if remnant_voxels < _MIN_REMNANT_FRACTION * total_voxels:
        raise ResectionLeakError(
            f"the resections together would remove {100.0 * resected_voxels / total_voxels:.1f} % of the liver: "
            "they leave no remnant. Check that each surface cuts through the parenchyma"
        )
    for number in range(len(surfaces)):
        if per_resection[number] and not exclusive[number] and not any(f"resection {number + 1} " in f for f in findings):
            findings.append(f"resection {number + 1} removes nothing that the other resections do not already remove")

    # Tumours: which resection holds each; cuts by any surface; tumours left in the remnant.
    table = np.zeros((n_tumours, len(counts)), np.int64)
    np.add.at(table, (tumour_of, voxel_bits[tumour_flat]), 1)
    in_resection = table @ member  # (tumours, resections) voxels
    left = table[:, 0]
    tumour_resections = tuple(
        int(np.argmax(row)) if row.max(initial=0) > 0 else None for row in in_resection
    )
    cuts = []
    for number in range(len(surfaces)):
        cut = _tumour_cut(keys[number], grid, tumour_ids)
        if cut is not None:
            identifier, voxel = cut
            point = index_to_physical(reference, grid.coords(np.array([voxel])).astype(float))[0]
            name = _tumour_name(identifier, first_mesh_id, liver_value)
            cuts.append(f"the surface of resection {number + 1} passes through {name} (near {_mm(point)})")
    findings[:0] = cuts
    for tumour in range(n_tumours):
        if tumour_resections[tumour] is None:
            findings.append(f"tumour {tumour + 1} is not removed by any resection: it lies in the remnant")
        elif left[tumour]:
            findings.append(f"tumour {tumour + 1} lies partly in the remnant ({left[tumour] * voxel_ml:.2f} ml)")
    warnings = list(findings)
    remnant_percent = 100.0 * remnant_voxels / total_voxels
    if remnant_percent < 30.0:
        warnings.append(f"the remnant is {remnant_percent:.1f} % of the liver: below 30 % (the usual minimum)")
    for text in warnings:
        log.warning("%s", text)

    if conflicts:
        warnings.append(
            f"{conflicts} barrier voxels touch both sides of a surface without the surface between them; they "
            "were given to the majority side"
        )
    codes = _memo(lambda: (liver.view(np.uint8) + (voxel_bits != 0).view(np.uint8)).reshape(crop.shape))
    return _result(
        MultiVolumetry,
        liver_label,
        box,
        codes,
        resected_voxels=resected_voxels,
        total_voxels=total_voxels,
        tumour_voxels=int(np.count_nonzero(tumour_ids)),
        seeds_used=index_to_physical(liver_label, grid.coords(np.array(seed_flat, np.int64)) + offset),
        barrier_voxels=len(barrier_flat),
        warnings=tuple(warnings),
        cuts_tumour=bool(cuts),
        tumour_in_remnant_ml=float(left.sum()) * voxel_ml,
        resection_voxels=tuple(int(v) for v in per_resection),
        resection_ml=tuple(float(v) * voxel_ml for v in per_resection),
        exclusive_voxels=exclusive,
        overlap_voxels=overlap_voxels,
        overlap_ml=overlap_voxels * voxel_ml,
        membership=voxel_bits.reshape(crop.shape),
        box=box,
        tumour_resections=tumour_resections,
        findings=tuple(findings),
    )


def _memo(function):
    """``function`` computed on the first call, then its result (the masks' codes: as
    resection_volumes', 0 outside the liver, 1 remnant, 2 resected)."""
    result = []

    def once():
        if not result:
            result.append(function())
        return result[0]

    return once


def _popcount(values: np.ndarray) -> np.ndarray:
    values = np.asarray(values, np.uint32)
    return np.unpackbits(values.view(np.uint8).reshape(-1, 4), axis=1).sum(axis=1) if values.size else values


def _resection_side(edges, number, seeds, n_nodes, connected_components, coo_matrix) -> np.ndarray:
    """1 for the components on the resected side of surface ``number`` (0 elsewhere).

    The components joined to the seeds' across the other surfaces only: what the growth
    of :func:`resection_volumes` reaches with this surface alone as the barrier. A crossing
    of this surface with that region on both sides means the surface does not separate
    the liver (as :func:`liverplan.kernels.sides.leak_crossings`).
    """
    other = edges[edges[:, 2] != number]
    graph = coo_matrix((np.ones(len(other)), (other[:, 0], other[:, 1])), shape=(n_nodes, n_nodes))
    _, label = connected_components(graph, directed=False)
    seeds = np.asarray(seeds)
    grown = np.isin(label, label[seeds])
    grown[0] = False
    mine = edges[edges[:, 2] == number]
    leaks = grown[mine[:, 0]] & grown[mine[:, 1]]
    if leaks.any():
        each = label[mine[leaks, 0]] == label[mine[leaks, 1]]
        if not each.any():
            raise InvalidPlanError(
                f"the surface of resection {number + 1} separates its own tumours (they lie on both of its sides): "
                "give each group of tumours its own resection"
            )
        raise ResectionLeakError(
            f"the surface of resection {number + 1} does not cut through the parenchyma: the part it removes "
            f"is joined to the rest of the liver around it ({int(each.sum())} places). No volume is reported: "
            "extend the surface beyond the liver boundary"
        )
    return grown.astype(np.uint32)
