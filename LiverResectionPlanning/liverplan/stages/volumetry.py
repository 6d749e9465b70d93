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
"""

from __future__ import annotations

import logging
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
import SimpleITK as sitk
import vtk

from ..errors import InputError, InvalidPlanError, ResectionLeakError
from ..kernels.barrier import (
    SurfaceCrossings,
    as_triangle_mesh,
    barrier_mask,
    mirrors,
    occupied_blocks,
    surface_crossings,
    to_index,
)
from ..kernels.geometry import as_points, index_to_physical, label_from_surface, physical_to_index
from ..kernels.sides import SegmentSet, VoxelGrid, assign_sides, hit_segments, leak_crossings
from .extension import extend_edges

__all__ = [
    "Volumetry",
    "resection_volumes",
    "case_labelmap",
    "barrier_mask",
    "surface_crossings",
    "SurfaceCrossings",
    "MultiVolumetry",
    "multi_resection_volumes",
]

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


#: Label images kept by :func:`case_labelmap` (a case or two, at one or two spacings).
LABELMAP_CACHE_SIZE = 4
_labelmaps: OrderedDict = OrderedDict()


def case_labelmap(case, spacing_mm=None) -> sitk.Image:
    """``case.labelmap(spacing_mm)``, voxelised once and reused while the case is unchanged.

    A drag edits the resection surface, never the case: re-evaluating a plan would
    otherwise voxelise the same liver and tumours again (a third of a second on
    liver-case-a). Keyed by the case object, the spacing and the modification times of
    its meshes and the identity of its label images, so a case whose meshes were edited
    (``Modified()``) is voxelised again. The returned image is shared: do not modify it.
    """
    spacing = None if spacing_mm is None else tuple(np.broadcast_to(np.asarray(spacing_mm, float), (3,)))
    meshes = [case.liver, *case.tumours]
    key = (
        id(case),
        spacing,
        tuple(mesh.GetMTime() if isinstance(mesh, vtk.vtkPolyData) else id(mesh) for mesh in meshes),
        id(case.liver_label),
        id(case.tumour_label),
    )
    entry = _labelmaps.get(key)
    if entry is not None and entry[0] is case:
        _labelmaps.move_to_end(key)
        return entry[1]
    label = case.labelmap(spacing_mm)
    # The entry holds the case, so its id (and its images' ids) cannot be reused meanwhile.
    _labelmaps[key] = (case, label)
    _shared_labels[id(label)] = (label, {})
    while len(_labelmaps) > LABELMAP_CACHE_SIZE:
        _, (_, evicted) = _labelmaps.popitem(last=False)
        _shared_labels.pop(id(evicted), None)
    return label


#: For the label images :func:`case_labelmap` shares (read-only by contract): the liver's
#: bounding box per liver value, found once per case rather than by a scan of the whole
#: image at every call. Keyed by the image's id; the entry holds the image.
_shared_labels: dict = {}


def _case_voxels(liver_label, crop, reference, tumours, liver_value, box):
    """What resection_volumes reads of the case on the liver box, whatever the surface:
    (liver flags, largest label, tumour ids, their flat indices, occupied blocks, liver
    voxel count), all read-only. Kept with a shared case labelmap while its tumour meshes
    are unchanged (object and modification time), so a re-evaluation makes no pass over
    the box for them."""
    entry = _shared_labels.get(id(liver_label))
    cacheable = entry is not None and entry[0] is liver_label and (
        tumours is None or isinstance(tumours, (list, tuple, vtk.vtkPolyData))
    )
    if cacheable:
        meshes = [tumours] if isinstance(tumours, vtk.vtkPolyData) else list(tumours or ())
        key = ("case voxels", liver_value, tuple((id(m), m.GetMTime() if isinstance(m, vtk.vtkPolyData) else None) for m in meshes))
        found = entry[1].get(key)
        if found is not None and all(a is b for a, b in zip(found[0], meshes)):
            return found[1]
    liver = crop.ravel() >= liver_value
    largest_label = int(crop.max())
    tumour_ids = _tumour_voxels(crop, reference, tumours, liver, liver_value, largest_label + 1, liver_label, box)
    voxels = (
        liver,
        largest_label,
        tumour_ids,
        np.flatnonzero(tumour_ids),
        occupied_blocks(crop, liver_value),
        int(np.count_nonzero(liver)),
    )
    if cacheable:
        for array in (voxels[0], voxels[2], voxels[3], voxels[4]):
            array.setflags(write=False)
        entry[1][key] = (meshes, voxels)  # holds the meshes: their ids are not reused meanwhile
    return voxels


def _cached_liver_box(liver_label: sitk.Image, array: np.ndarray, liver_value: int):
    entry = _shared_labels.get(id(liver_label))
    if entry is None or entry[0] is not liver_label:
        return _liver_box(array, liver_value)
    boxes = entry[1]
    if liver_value not in boxes:
        boxes[liver_value] = _liver_box(array, liver_value)
    return boxes[liver_value]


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


def _boundary_points(points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    edges = np.sort(triangles[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    unique, counts = np.unique(edges, axis=0, return_counts=True)
    return points[np.unique(unique[counts == 1])]


def _mm(point) -> str:
    return "(" + ", ".join(f"{v:.1f}" for v in point) + ") mm"


class _Regions:
    """Growths through the liver minus the barrier: the label crop with the barrier
    written above every label, made an image once for every growth of a call (the
    tumours, the voxels they missed, each tumour group).

    A flood fill (SimpleITK ConnectedThreshold, face connectivity) costs what it reaches,
    the part to resect: a labelling of all components of the box cost more whenever the
    resected part is small beside the liver (parenchyma-sparing plans).
    """

    def __init__(self, work: np.ndarray, lower: int, upper: int) -> None:
        self.image = sitk.GetImageFromArray(work)
        self.lower, self.upper = float(lower), float(upper)
        self.shape = work.shape

    def grow(self, seed_flat: np.ndarray) -> np.ndarray:
        """Flat boolean array (owned): the voxels face-connected to a seed within the range."""
        k, rest = np.divmod(np.asarray(seed_flat, dtype=np.int64), self.shape[1] * self.shape[2])
        j, i = np.divmod(rest, self.shape[2])
        grown = sitk.ConnectedThreshold(
            self.image,
            seedList=[(int(a), int(b), int(c)) for a, b, c in zip(i, j, k)],
            lower=self.lower,
            upper=self.upper,
            replaceValue=1,
            connectivity=sitk.ConnectedThresholdImageFilter.FaceConnectivity,
        )
        return sitk.GetArrayViewFromImage(grown).ravel() > 0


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


def _tumour_voxels(
    crop, reference, tumours, liver, liver_value, first_mesh_id, liver_label, box
) -> np.ndarray:
    """Tumour id per voxel of the crop (0: none), restricted to the liver: label values
    above ``liver_value``, then ``first_mesh_id + n`` for tumour n of ``tumours`` (voxel
    centres inside mesh n, or value n + 1 of a tumour label image on the same grid)."""
    if isinstance(tumours, sitk.Image):
        _check_same_grid(tumours, liver_label)
        values = sitk.GetArrayViewFromImage(tumours)[box].ravel().astype(np.int64)
        if values.min(initial=0) < 0:
            raise InputError(
                "the tumour label image has negative values: use 0 outside, 1, 2, ... for the tumours"
            )
        ids = np.where(crop.ravel() > liver_value, crop.ravel(), 0).astype(np.uint32)
        extra = liver & (values > 0) & (ids == 0)
        ids[extra] = first_mesh_id + values[extra] - 1
        return ids
    meshes = [] if tumours is None else [tumours] if isinstance(tumours, vtk.vtkPolyData) else list(tumours)
    dtype = np.uint8 if first_mesh_id + len(meshes) <= 255 else np.uint32
    ids = crop.ravel().astype(dtype, copy=True)
    ids[ids <= liver_value] = 0
    for number, mesh in enumerate(meshes):
        if not isinstance(mesh, vtk.vtkPolyData):
            raise InputError(
                f"tumours[{number}] must be a closed vtkPolyData surface, got {type(mesh).__name__}"
            )
        inside = _inside_mesh(mesh, reference)
        ids[inside & liver & (ids == 0)] = first_mesh_id + number
    return ids


#: Voxelised tumour meshes kept by ``_inside_mesh`` (the tumours of a case on its grid do
#: not change while a surgeon edits the surface).
_VOXELISED_CACHE_SIZE = 8
_voxelised: OrderedDict = OrderedDict()


def _inside_mesh(mesh: vtk.vtkPolyData, reference: sitk.Image) -> np.ndarray:
    """Flat boolean array: the voxel centres of ``reference`` inside the closed mesh.

    Reused while the mesh (object and modification time) and the grid (size, origin,
    spacing, direction) are unchanged; read-only.
    """
    key = (
        id(mesh),
        mesh.GetMTime(),
        reference.GetSize(),
        reference.GetOrigin(),
        reference.GetSpacing(),
        reference.GetDirection(),
    )
    entry = _voxelised.get(key)
    if entry is not None and entry[0] is mesh:
        _voxelised.move_to_end(key)
        return entry[1]
    inside = sitk.GetArrayFromImage(label_from_surface(mesh, reference)).ravel() > 0
    inside.setflags(write=False)
    _voxelised[key] = (mesh, inside)  # holds the mesh, so its id is not reused meanwhile
    while len(_voxelised) > _VOXELISED_CACHE_SIZE:
        _voxelised.popitem(last=False)
    return inside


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
    regions = _Regions(work, liver_value, barrier_label - 1)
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


def _check_same_grid(image: sitk.Image, liver_label: sitk.Image) -> None:
    same = (
        image.GetDimension() == 3
        and image.GetSize() == liver_label.GetSize()
        and np.allclose(image.GetOrigin(), liver_label.GetOrigin(), atol=1e-4)
        and np.allclose(image.GetSpacing(), liver_label.GetSpacing(), rtol=1e-6)
        and np.allclose(image.GetDirection(), liver_label.GetDirection(), atol=1e-6)
    )
    if not same:
        raise InputError(
            "the tumour label image is not on the liver label image's grid (size, origin, spacing and "
            "direction must match): resample it onto the liver label image"
        )
    if image.GetPixelID() in (sitk.sitkFloat32, sitk.sitkFloat64):
        raise InputError("the tumour label image holds floating-point values: pass an integer label image")


# --- Several resections at once (issue 12): every surface a barrier in one labelling ---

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
    from ..kernels.sides import is_touched, neighbours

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
    crossings, keys, sums = [], [], []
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
        hit_keys, hit_sums = hit_segments(found, grid)
        keys.append(hit_keys)
        sums.append(hit_sums)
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
    for number, found in enumerate(crossings):
        rows = np.flatnonzero(~found.on_centre)
        for axis in range(3):
            mine = rows[found.axis[rows] == axis]
            lower_a = np.floor(found.index[mine, axis]).astype(np.int64)
            inside = (lower_a >= 0) & (lower_a <= grid.size[axis] - 2)
            mine, lower_a = mine[inside], lower_a[inside]
            lower = found.marked[mine].copy()
            lower[:, axis] = lower_a
            lower_flat = grid.flat(lower)
            key = lower_flat * 3 + axis
            position = np.minimum(np.searchsorted(keys[number], key), len(keys[number]) - 1)
            single = touch_count[np.minimum(np.searchsorted(all_keys, key), len(all_keys) - 1)] == 1
            keep = (sums[number][position] != 0) & single
            lower_a, lower_flat = lower_a[keep], lower_flat[keep]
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
    coords = grid.coords(barrier_flat)
    for axis in range(3):
        for step in (-1, 1):
            neighbour, valid, key = neighbours(barrier_flat, grid, axis, step, coords=coords)
            neighbour = np.where(valid, neighbour, 0)
            in_liver = valid & liver[neighbour]
            crossed = is_touched(key, touched)
            plain = in_liver & free[neighbour]
            votes.append(np.flatnonzero(plain & ~crossed) * n_nodes + component[neighbour[plain & ~crossed]])
            across.append(np.stack([np.flatnonzero(plain & crossed), component[neighbour[plain & crossed]]], 1))
            link = np.flatnonzero(in_liver & barrier[neighbour] & ~crossed)
            links_from.append(link)
            links_to.append(np.searchsorted(barrier_flat, neighbour[link]))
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
    # Scratch flags, set and reset locally (no sort of the voxels per surface).
    mask, grown, centre = (np.zeros(liver.size, bool) for _ in range(3))
    scratch = np.zeros(liver.size, np.uint8)
    steps = np.concatenate([grid.strides, -grid.strides])
    for number, found in enumerate(crossings):
        marked = grid.flat(found.marked)
        mask[marked] = True
        own = barrier_flat[mask[barrier_flat]]  # sorted and unique, as barrier_flat
        mask[marked] = False
        if not len(own):
            continue
        flag = np.uint16(1 << number)
        # assign_sides reads the masks at the voxels and their face neighbours only
        # (and at voxel 0, where it points the neighbours outside the grid).
        near = (own[:, None] + steps).ravel()
        near = np.concatenate([[0], own, near[(near >= 0) & (near < liver.size)]])
        mask[own] = True
        grown[near] = (voxel_bits[near] & flag) > 0
        centre[marked[found.on_centre]] = True
        on_centre = centre[own]
        centre[marked[found.on_centre]] = False
        own_keys = SegmentSet(keys[number], liver.size, bits=scratch)
        sides, disagree = assign_sides(own, on_centre, liver, mask, grown, grid, own_keys)
        own_keys.remove(keys[number])
        voxel_bits[own] = np.where(sides, voxel_bits[own] | flag, voxel_bits[own] & ~flag)
        mask[own] = False
        grown[near] = False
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
