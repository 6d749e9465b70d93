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

Label convention (:mod:`liverplan.cases.case`): 0 background, ``liver_value`` (1) parenchyma,
values above it tumours. The liver's total volume holds the tumours; tumour voxels are
resected with the tumour and their volume is also reported on its own.

This module holds one surface's volumetry: the :class:`Volumetry` result (with its masks
made on first read) and :func:`resection_volumes`. What is read of the label image whatever
the surface (the shared case labelmap, the liver box, the tumour voxels) is in
:mod:`liverplan.stages.labelmaps`; several surfaces at once in
:mod:`liverplan.stages.multivolumetry`.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import SimpleITK as sitk

from ..errors import InputError, InvalidPlanError, ResectionLeakError
from ..kernels.barrier import as_triangle_mesh, mirrors, surface_crossings, to_index
from ..kernels.geometry import as_points, index_to_physical, physical_to_index
from ..kernels.sides import SegmentSet, VoxelGrid, assign_sides, hit_segments, leak_crossings
from .extension import extend_edges
from .labelmaps import _cached_liver_box, _case_voxels, _check_label, _Regions, _shared_entry, _sub_reference

__all__ = ["Volumetry", "resection_volumes"]

log = logging.getLogger(__name__)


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
        UInt8 masks (1 inside) on the label image's grid. Built on first read from the
        liver box (then kept): a result read for its numbers only allocates no full-size
        image. A ``Volumetry`` may also be constructed with the images themselves.
    seeds_used : (n, 3) float ndarray
        Physical centres (LPS, mm) of the voxels the growth started from.
    barrier_voxels : int
        Liver voxels the resection surface was rasterised into (then given to a side).
    warnings : tuple of str
        Things the user should know: a cut through a tumour (first), tumours left in the
        remnant, a remnant below 30 %, barrier voxels with an ambiguous side.
    cuts_tumour : bool
        The surface passes between two tumour voxels: the plan is not valid. The volumes
        are those of the two sides of the surface as given, the resected side being the
        one holding each tumour's centre; the tumour voxels across the surface are counted
        in the remnant (``tumour_in_remnant_ml``).
    tumour_in_remnant_ml : float
        Tumour volume on the remnant side (0 for a valid plan).
    spacing_mm : tuple of float
        The label image's voxel spacing (i, j, k).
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
    cuts_tumour: bool = False
    tumour_in_remnant_ml: float = 0.0
    spacing_mm: tuple = ()

    def volumes(self) -> dict:
        """The plan's ``volumes`` entry: millilitres, remnant percentage, barrier voxels and
        the voxel spacing (mm), as plain floats and ints (plan files, ``--json``)."""
        return {
            "resected_ml": float(self.resected_ml),
            "remnant_ml": float(self.remnant_ml),
            "total_ml": float(self.total_ml),
            "remnant_percent": float(self.remnant_percent),
            "tumour_ml": float(self.tumour_ml),
            "barrier_voxels": int(self.barrier_voxels),
            "spacing_mm": [float(s) for s in self.spacing_mm],
        }


def _boundary_points(points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    edges = np.sort(triangles[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    unique, counts = np.unique(edges, axis=0, return_counts=True)
    return points[np.unique(unique[counts == 1])]


def _mm(point) -> str:
    return "(" + ", ".join(f"{v:.1f}" for v in point) + ") mm"


def _seed_voxels(seeds, liver_label, full, offset, grid, liver_value, barrier) -> np.ndarray:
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


def _tumour_name(identifier: int, first_mesh_id: int, liver_value: int) -> str:
    if identifier >= first_mesh_id:
        return f"tumour {identifier - first_mesh_id + 1}"
    return f"tumour {identifier - liver_value} (label {identifier})"


def resection_volumes(
    liver_label, surface, *, tumours=None, seeds=None, liver_value: int = 1, edge_extension_mm: float = 0.0
) -> Volumetry:
    """Resected and remnant volumes of the liver cut by a resection surface.

    Parameters
    ----------
    liver_label : SimpleITK.Image
        Integer label image (any origin, spacing, direction): 0 background,
        ``liver_value`` parenchyma, values above it tumours (:mod:`liverplan.cases.case`).
        Values between 1 and ``liver_value - 1`` are not liver.
    surface : vtkPolyData
        The resection surface, a triangle mesh in the image's physical space (LPS, mm).
        It must cut through the parenchyma: its edge outside the liver. Its orientation
        does not matter for the volumes.
    tumours : sequence of vtkPolyData, or SimpleITK.Image, optional
        Closed tumour surfaces, or a tumour label image on the same grid (0 outside,
        n + 1 in tumour n); the liver voxels inside them are tumour too.
    seeds : (n, 3) array_like, optional
        Points (LPS, mm) in the part to resect. Default: the tumour voxels (the growth
        starts from every tumour; no click needed).
    liver_value : int
        Parenchyma label.
    edge_extension_mm : float
        Continue the surface beyond its edge by this much (tangentially, see
        :func:`liverplan.stages.extension.extend_edges`) before rasterising it. A surface fitted to
        a contour on the liver surface has its edge on the liver surface only up to the
        fit's error (tenths of a millimetre); 1-2 voxels of extension let it cut through
        the voxelised liver. 0 (the default) uses the surface as given.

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
    InvalidPlanError
        The surface separates the tumours from each other (default seeds).
    """
    _check_label(liver_label, liver_value)
    points, triangles = as_triangle_mesh(surface)
    if not np.isfinite(edge_extension_mm) or edge_extension_mm < 0:
        raise InputError(f"edge_extension_mm must be a non-negative number, got {edge_extension_mm}")
    points, triangles = extend_edges(points, triangles, float(edge_extension_mm))
    full = sitk.GetArrayViewFromImage(liver_label)
    box = _cached_liver_box(liver_label, full, liver_value)
    offset = np.array([s.start for s in box[::-1]], dtype=np.int64)
    reference = _sub_reference(liver_label, box)
    crop = np.array(full[box])
    grid = VoxelGrid(reference.GetSize())
    # (3, n): reductions per axis over contiguous rows (over a length-3 axis they are slow).
    coordinates = np.ascontiguousarray(to_index(liver_label, points).T)
    image_size = np.array(liver_label.GetSize())
    if np.any(coordinates.max(axis=1) < -0.5) or np.any(coordinates.min(axis=1) > image_size - 0.5):
        raise InputError(
            "the resection surface lies outside the label image: are the surface and the image in the "
            "same frame (LPS, mm)?"
        )
    # Only the triangles near the liver can touch a segment with a liver end: the barrier,
    # the sides and the leak check read no other (barrier.triangles_near).
    coordinates -= offset[:, None]
    index_points = coordinates.T
    liver, largest_label, tumour_ids, tumour_flat, occupied, total_voxels = _case_voxels(
        liver_label, crop, reference, tumours, liver_value, box
    )
    first_mesh_id = largest_label + 1
    crossings = surface_crossings(index_points, triangles, grid.size, flip=mirrors(liver_label), occupied=occupied)
    # Work near the surface only: the marked voxels in the liver, not a pass over the box.
    marked = grid.flat(crossings.marked)
    barrier_flat = np.unique(marked[liver[marked]])
    barrier = np.zeros(liver.size, bool)
    barrier[barrier_flat] = True
    if len(barrier_flat) == 0:
        raise ResectionLeakError(
            "the resection surface does not pass through the liver: no volume can be separated; "
            "move the surface into the parenchyma"
        )
    hit_keys, hit_sums = hit_segments(crossings, grid)
    cut = _tumour_cut(hit_keys, grid, tumour_ids)

    barrier_label = largest_label + 1
    work = crop if barrier_label <= np.iinfo(crop.dtype).max else crop.astype(np.uint32)
    work.ravel()[barrier_flat] = barrier_label
    regions = _Regions(work, liver_value, barrier_label - 1, shared=_shared_entry(liver_label), tumour_flat=tumour_flat)
    del work
    warnings: list[str] = []
    if seeds is not None:
        seed_flat = _seed_voxels(seeds, liver_label, full, offset, grid, liver_value, barrier)
        grown = regions.grow(seed_flat)
        groups = [seed_flat]
    else:
        grown, seed_flat, groups = _grow_from_tumours(
            regions, tumour_ids, barrier, grid, reseed=cut is None, tumour_flat=tumour_flat
        )

    on_surface = np.isin(barrier_flat, grid.flat(crossings.marked[crossings.on_centre]))
    resected_barrier, conflicts = assign_sides(
        barrier_flat, on_surface, liver, barrier, grown, grid, SegmentSet(hit_keys, liver.size)
    )
    leaks = leak_crossings(crossings, grid, hit_keys, hit_sums, liver, barrier, grown)
    if len(leaks):
        if len(groups) > 1:
            _check_tumours_together(regions, groups, crossings, grid, hit_keys, hit_sums, liver, barrier)
        raise _leak_error(crossings.index[leaks] + offset, liver_label, points, triangles, full, liver_value)

    resected = grown  # owned here (a comparison's result)
    resected[barrier_flat[resected_barrier]] = True
    # 0 outside the liver, 1 remnant, 2 resected: both masks from one crop-sized array.
    codes = liver.view(np.uint8) + resected.view(np.uint8)
    codes.shape = crop.shape
    resected_voxels = int(np.count_nonzero(resected))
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
    missing_tumour = tumour_flat[~resected[tumour_flat]]
    tumour_in_remnant_ml = len(missing_tumour) * voxel_ml
    if cut is not None:
        identifier, voxel = cut
        point = index_to_physical(reference, grid.coords(np.array([voxel])).astype(float))[0]
        warnings.insert(
            0,
            f"the resection surface passes through {_tumour_name(identifier, first_mesh_id, liver_value)} "
            f"(near {_mm(point)}): {tumour_in_remnant_ml:.2f} ml of tumour lie on the remnant side. The plan is "
            "not valid: move the surface outside the tumour",
        )
    elif len(missing_tumour):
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
    return _result(
        Volumetry,
        liver_label,
        box,
        codes,
        resected_voxels=resected_voxels,
        total_voxels=total_voxels,
        tumour_voxels=len(tumour_flat),
        seeds_used=index_to_physical(liver_label, grid.coords(seed_flat) + offset),
        barrier_voxels=len(barrier_flat),
        warnings=tuple(warnings),
        cuts_tumour=cut is not None,
        tumour_in_remnant_ml=tumour_in_remnant_ml,
    )


def _result(kind, liver_label, box, codes, /, *, resected_voxels, total_voxels, tumour_voxels, **fields):
    """A :class:`Volumetry` (or ``kind``, a subclass) from voxel counts: the volumes,
    percentages and lazy masks (``codes`` on the liver box: 0 outside the liver, 1
    remnant, 2 resected; or a function making them) of both volumetry functions."""
    voxel_ml = float(np.prod(liver_label.GetSpacing())) / 1000.0
    remnant_voxels = total_voxels - resected_voxels
    return kind(
        resected_ml=resected_voxels * voxel_ml,
        remnant_ml=remnant_voxels * voxel_ml,
        total_ml=total_voxels * voxel_ml,
        tumour_ml=tumour_voxels * voxel_ml,
        remnant_percent=100.0 * remnant_voxels / total_voxels,
        resected_voxels=resected_voxels,
        remnant_voxels=remnant_voxels,
        total_voxels=total_voxels,
        resected_mask=_BoxMask(codes, 2, box, liver_label),
        remnant_mask=_BoxMask(codes, 1, box, liver_label),
        spacing_mm=tuple(float(v) for v in liver_label.GetSpacing()),
        **fields,
    )


class _BoxMask:
    """A full-size mask kept as the liver box's codes (0 outside the liver, 1 remnant,
    2 resected) until it is first read: numbers alone never pay for full-size images."""

    __slots__ = ("codes", "value", "box", "size", "origin", "spacing", "direction")

    def __init__(self, codes: np.ndarray, value: int, box, image: sitk.Image) -> None:
        self.codes, self.value, self.box = codes, value, box
        self.size, self.origin = image.GetSize(), image.GetOrigin()
        self.spacing, self.direction = image.GetSpacing(), image.GetDirection()

    def image(self) -> sitk.Image:
        if callable(self.codes):  # made on first read (shared by the result's masks)
            self.codes = self.codes()
        mask = sitk.Image(self.size, sitk.sitkUInt8)
        mask.SetOrigin(self.origin)
        mask.SetSpacing(self.spacing)
        mask.SetDirection(self.direction)
        # Pasting the crop in place is cheaper than building the full array in numpy.
        box = self.box
        mask[box[2], box[1], box[0]] = sitk.GetImageFromArray((self.codes == self.value).view(np.uint8))
        return mask


class _MaskField:
    """Data descriptor of a Volumetry mask field: a :class:`_BoxMask` given to the
    constructor becomes its SimpleITK image on first read (then kept)."""

    def __init__(self, name: str) -> None:
        self.name = name

    def __get__(self, instance, owner=None):
        if instance is None:
            return self
        value = instance.__dict__[self.name]
        if isinstance(value, _BoxMask):
            value = value.image()
            instance.__dict__[self.name] = value
        return value

    def __set__(self, instance, value) -> None:
        instance.__dict__[self.name] = value  # the frozen dataclass only sets it in __init__


Volumetry.resected_mask = _MaskField("resected_mask")
Volumetry.remnant_mask = _MaskField("remnant_mask")


def _grow_from_tumours(regions, tumour_ids, barrier, grid, *, reseed: bool, tumour_flat=None):
    """Growth from every tumour: one seed per tumour (its voxel nearest to its centroid),
    then, when ``reseed`` (no tumour is cut), the tumour voxels the growth missed (tumour
    islands joined to the rest only across the surface)."""
    flat = np.flatnonzero(tumour_ids) if tumour_flat is None else tumour_flat
    flat = flat[~barrier[flat]]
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
    grown = regions.grow(seed_flat)
    missed = flat[~grown[flat]]
    if reseed and len(missed):
        grown = grown | regions.grow(missed)
        seed_flat = np.concatenate([seed_flat, missed])
    return grown, seed_flat, groups


def _tumour_cut(hit_keys, grid, tumour_ids) -> tuple[int, int] | None:
    """(tumour id, voxel) where the surface passes between two tumour voxels, or None."""
    lower, axis = np.divmod(hit_keys, 3)
    upper = lower + grid.strides[axis]
    both = np.flatnonzero((tumour_ids[lower] > 0) & (tumour_ids[upper] > 0))
    if len(both) == 0:
        return None
    middle = lower[both[len(both) // 2]]
    return int(tumour_ids[middle]), int(middle)


def _check_tumours_together(regions, groups, crossings, grid, hit_keys, hit_sums, liver, barrier) -> None:
    """When growth from all tumours leaks, tell apart a surface that separates tumours."""
    for members in groups:
        grown = regions.grow(members[:1])
        if len(leak_crossings(crossings, grid, hit_keys, hit_sums, liver, barrier, grown)):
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
