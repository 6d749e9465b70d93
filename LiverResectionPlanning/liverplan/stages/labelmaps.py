"""The liver label image as the volumetry reads it, whatever the surface (METHOD.md section 5).

:func:`case_labelmap` voxelises a case once and shares the label image while the case is
unchanged; for such a shared image the liver's bounding box (the "liver box" every
volumetry works on) and the voxels read on it (liver flags, tumour ids, occupied blocks)
are found once, not at every re-evaluation of an edited surface. Also the checks of a
label image and of a tumour label image on its grid, the tumour meshes voxelised on the
box (kept while the mesh is unchanged), and the growths through the liver minus a barrier
(:class:`_Regions`: on a shared image, the last growth's box is reused when it provably
holds the whole growth).

Label convention (:mod:`liverplan.cases.case`): 0 background, ``liver_value`` (1) parenchyma,
values above it tumours. Arrays are numpy's (k, j, i) order of the SimpleITK image.
"""

from __future__ import annotations

from collections import OrderedDict

import numpy as np
import SimpleITK as sitk
from vtkmodules.vtkCommonDataModel import vtkPolyData

from ..errors import InputError
from ..kernels.barrier import occupied_blocks
from ..kernels.geometry import label_from_surface

__all__ = ["case_labelmap", "LABELMAP_CACHE_SIZE"]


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
        tuple(mesh.GetMTime() if isinstance(mesh, vtkPolyData) else id(mesh) for mesh in meshes),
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


def _shared_entry(liver_label):
    """The per-image cache of a label image :func:`case_labelmap` shares, or None."""
    entry = _shared_labels.get(id(liver_label))
    return entry[1] if entry is not None and entry[0] is liver_label else None


class _Regions:
    """Growths through the liver minus the barrier on the label crop with the barrier
    written above every label (``work``, (k, j, i)), for every growth of a call (the
    tumours, the voxels they missed, each tumour group).

    A flood fill (SimpleITK ConnectedThreshold, face connectivity) costs what it reaches,
    the part to resect: a labelling of all components of the box cost more whenever the
    resected part is small beside the liver (parenchyma-sparing plans). On a label image
    :func:`case_labelmap` shares (``shared``: its cache), the box of the last growth,
    grown by :data:`_HINT_MARGIN` voxels and holding every tumour voxel, is labelled
    first (``scipy.ndimage.label``, face connectivity): when the seeds' components there
    have no free face neighbour outside the box, they are the whole growth, exactly (no
    free path leaves them); otherwise the flood fill runs. A re-evaluation after a drag
    moves the resected part by a few voxels.
    """

    def __init__(self, work: np.ndarray, lower: int, upper: int, *, shared=None, tumour_flat=None) -> None:
        self.work = work
        self.lower, self.upper = lower, upper
        self.shape = work.shape
        self.image = None
        self.shared = shared
        self.record = shared is not None  # the first growth of a call gives the next call's box
        self.tumour_flat = tumour_flat

    def grow(self, seed_flat: np.ndarray) -> np.ndarray:
        """Flat boolean array (owned): the voxels face-connected to a seed within the range."""
        seed_flat = np.asarray(seed_flat, dtype=np.int64)
        hint = None if self.shared is None else self.shared.get(("growth box", self.lower, self.upper))
        if hint is not None:
            grown = self._grow_within(seed_flat, hint)
            if grown is not None:
                growths["within the hint box"] += 1
                return grown
        growths["flood fill"] += 1
        grown = self._flood(seed_flat)
        if self.record:
            box = _mask_box(grown.reshape(self.shape))
            if box is not None:
                self.shared[("growth box", self.lower, self.upper)] = box
        self.record = False
        return grown

    def _flood(self, seed_flat):
        if self.image is None:
            self.image = sitk.GetImageFromArray(self.work)
        k, rest = np.divmod(seed_flat, self.shape[1] * self.shape[2])
        j, i = np.divmod(rest, self.shape[2])
        grown = sitk.ConnectedThreshold(
            self.image,
            seedList=[(int(a), int(b), int(c)) for a, b, c in zip(i, j, k)],
            lower=float(self.lower),
            upper=float(self.upper),
            replaceValue=1,
            connectivity=sitk.ConnectedThresholdImageFilter.FaceConnectivity,
        )
        return sitk.GetArrayViewFromImage(grown).ravel() > 0

    def _grow_within(self, seed_flat, hint):
        """The growth from the labelling of the hint box, or None when it is not proven
        whole (a seed outside the box, or a free face neighbour of the grown part outside)."""
        from scipy import ndimage

        low, high = np.array(hint[0]) - _HINT_MARGIN, np.array(hint[1]) + _HINT_MARGIN
        if self.tumour_flat is not None and len(self.tumour_flat):
            # Kept with the case's (read-only) tumour voxels: the same array at every call.
            found = self.shared.get(("tumour box", self.shape))
            if found is None or found[0] is not self.tumour_flat:
                found = (self.tumour_flat, _flat_box(self.tumour_flat, self.shape))
                self.shared[("tumour box", self.shape)] = found
            low, high = np.minimum(low, found[1][0]), np.maximum(high, found[1][1])
        low, high = np.maximum(low, 0), np.minimum(high, self.shape)
        seeds = np.stack(np.unravel_index(seed_flat, self.shape), axis=1)
        if not np.all((seeds >= low) & (seeds < high)):
            return None
        if np.prod(high - low) > _HINT_FRACTION * np.prod(self.shape):
            return None  # no cheaper than the flood fill, and more memory
        box = tuple(slice(int(a), int(b)) for a, b in zip(low, high))
        part = self.work[box]
        labels = np.empty(part.shape, np.uint16)  # 2 bytes a voxel: the call's peak stays the flood fill's
        try:
            ndimage.label((part >= self.lower) & (part <= self.upper), output=labels)
        except RuntimeError:  # more than 65,535 pieces
            return None
        chosen = np.unique(labels[tuple((seeds - low).T)])
        if chosen[0] == 0:
            return None  # a seed off the range: the flood fill decides
        grown_part = labels == chosen[0]
        for label in chosen[1:]:
            grown_part |= labels == label
        for axis in range(3):
            for side in (0, 1):
                at = (low[axis] - 1) if side == 0 else high[axis]
                if at < 0 or at >= self.shape[axis]:
                    continue
                face = [slice(None)] * 3
                face[axis] = 0 if side == 0 else -1
                outside = list(box)
                outside[axis] = int(at)
                beyond = self.work[tuple(outside)]
                if np.any(grown_part[tuple(face)] & (beyond >= self.lower) & (beyond <= self.upper)):
                    return None
        grown = np.zeros(self.shape, bool)
        grown[box] = grown_part
        if self.record:
            found = _mask_box(grown_part)
            self.shared[("growth box", self.lower, self.upper)] = (found[0] + low, found[1] + low)
        self.record = False
        return grown.ravel()


#: Voxels the box of the last growth is grown by for the next (a drag's step).
_HINT_MARGIN = 8
#: Largest hint box, as a fraction of the liver box: its labelling (2 bytes a voxel) and
#: masks then need no more memory than the flood fill's image copy, output and mask.
_HINT_FRACTION = 0.5
#: How the growths of this process were answered (read by the tests).
growths = {"within the hint box": 0, "flood fill": 0}


def _flat_box(flat, shape):
    """(low, high) (k, j, i) of flat indices, high exclusive."""
    coords = np.stack(np.unravel_index(flat, shape), axis=1)
    return coords.min(axis=0), coords.max(axis=0) + 1


def _mask_box(mask):
    """(low, high) (k, j, i) of a 3D bool array's True voxels (high exclusive), or None."""
    bounds = []
    for axis in range(3):
        along = np.flatnonzero(mask.any(axis=tuple(a for a in range(3) if a != axis)))
        if not len(along):
            return None
        bounds.append((along[0], along[-1] + 1))
    return np.array([b[0] for b in bounds]), np.array([b[1] for b in bounds])


def _case_voxels(liver_label, crop, reference, tumours, liver_value, box):
    """What resection_volumes reads of the case on the liver box, whatever the surface:
    (liver flags, largest label, tumour ids, their flat indices, occupied blocks, liver
    voxel count), all read-only. Kept with a shared case labelmap while its tumour meshes
    are unchanged (object and modification time), so a re-evaluation makes no pass over
    the box for them."""
    entry = _shared_labels.get(id(liver_label))
    cacheable = entry is not None and entry[0] is liver_label and (
        tumours is None or isinstance(tumours, (list, tuple, vtkPolyData))
    )
    if cacheable:
        meshes = [tumours] if isinstance(tumours, vtkPolyData) else list(tumours or ())
        key = ("case voxels", liver_value, tuple((id(m), m.GetMTime() if isinstance(m, vtkPolyData) else None) for m in meshes))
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
    meshes = [] if tumours is None else [tumours] if isinstance(tumours, vtkPolyData) else list(tumours)
    dtype = np.uint8 if first_mesh_id + len(meshes) <= 255 else np.uint32
    ids = crop.ravel().astype(dtype, copy=True)
    ids[ids <= liver_value] = 0
    for number, mesh in enumerate(meshes):
        if not isinstance(mesh, vtkPolyData):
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


def _inside_mesh(mesh: vtkPolyData, reference: sitk.Image) -> np.ndarray:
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
