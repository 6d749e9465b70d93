"""The files of a case manifest read into a :class:`liverplan.Case`: label images, meshes, DICOM SEG.

:func:`case_from_manifest` reads what :mod:`liverplan.cases.layouts` found. Label images of the
liver, tumours and Couinaud segments are put on one grid (size, origin, spacing,
direction): the first label image's, others resampled onto it with a warning. Each tumour label value and each 26-connected component of it is one tumour;
tumours are numbered by decreasing volume, ties by centroid x, y, z. A liver mesh beside a
liver label image must describe the same liver (volume within 5 %, centroids within 2 mm
or one voxel diagonal), else the case is refused: neither is chosen silently.

DICOM Segmentation (SEG) objects hold numbered segments, each with a label and a coded
*segmented property type* (SNOMED CT). :func:`dicom_seg_labels` maps each segment to a
structure, by its code when known (:data:`STRUCTURE_CODES`), else by its label text
("Liver", "Tumor 1", "Portal vein", "S5"); segments of neither (another organ) are left
out. :func:`read_dicom_seg` gives them as one label image (value = segment number) in LPS
millimetres, the DICOM patient frame. highdicom (with pydicom) is optional:
``pip install 'liverplan[dicom]'``.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import SimpleITK as sitk
from vtkmodules.vtkCommonDataModel import vtkPolyData

from ..errors import InputError
from ..kernels.geometry import (
    drop_small_regions,
    flip_frame,
    index_to_physical,
    split_regions,
    surface_from_label,
)
from .case import FIRST_TUMOUR_VALUE, LIVER_VALUE, Case, checked_case, on_grid
from .io import IMAGE_SUFFIXES, MESH_SUFFIXES, _suffix, read_image, read_mesh

__all__ = [
    "STRUCTURE_CODES",
    "SEG_SOP_CLASS",
    "case_from_manifest",
    "dicom_seg_labels",
    "read_dicom_seg",
]

log = logging.getLogger(__name__)

#: Segmentation Storage SOP class UID.
SEG_SOP_CLASS = "1.2.840.10008.5.1.4.1.1.66.4"
#: SNOMED CT codes of segmented property types -> structure.
STRUCTURE_CODES = {
    "10200004": "liver",  # Liver
    "108369006": "tumour",  # Neoplasm (tumour)
    "4147007": "tumour",  # Mass
    "52988006": "tumour",  # Lesion
    "14799000": "tumour",  # Neoplasm, metastatic
    "86049000": "tumour",  # Malignant neoplasm, primary
    "25370001": "tumour",  # Hepatocellular carcinoma
    "32764006": "portal",  # Portal vein
    "8993003": "hepatic",  # Hepatic vein
    "59820001": "vessels",  # Blood vessel
    "441457006": "cyst",  # Cyst
}


def _is_mesh_file(path) -> bool:
    return _suffix(Path(path), MESH_SUFFIXES) in MESH_SUFFIXES


class _Reader:
    """Reads each file of a manifest once; the structures of its label images."""

    def __init__(self, manifest) -> None:
        self.manifest = manifest
        self.images: dict[str, tuple[sitk.Image, np.ndarray]] = {}

    def image(self, entry):
        key = str(self.manifest.path_of(entry))
        if key not in self.images:
            from .names import is_dicom_file

            if Path(key).is_dir():
                image = _read_series(Path(key))
            elif _suffix(Path(key), IMAGE_SUFFIXES) not in IMAGE_SUFFIXES and is_dicom_file(Path(key)):
                image = read_dicom_seg(key)
            else:
                image = read_image(key)
            if image.GetNumberOfComponentsPerPixel() != 1:
                raise InputError(f"{key}: a colour or vector image, not a label image (one value per voxel)")
            array = sitk.GetArrayViewFromImage(image)
            if not np.issubdtype(array.dtype, np.integer):
                if not np.all(np.isfinite(array)) or np.any(array != np.round(array)):
                    raise InputError(f"{key}: not a label image (non-integer values): give masks or label images")
                array = array.astype(np.int64)
            self.images[key] = (image, array)
        return self.images[key]

    def onto(self, entry, reference: sitk.Image) -> str | None:
        """Put an entry's image on the grid of ``reference``; a warning when it was resampled."""
        key = str(self.manifest.path_of(entry))
        image, array = self.images[key]
        resampled, warning = on_grid(image, reference, key)
        if warning:
            self.images[key] = (resampled, sitk.GetArrayViewFromImage(resampled).astype(array.dtype, copy=False))
        return warning

    def structures(self, entry) -> dict[str, list[tuple[int, np.ndarray]]]:
        """Structure -> [(label value, boolean mask)] of one label image entry."""
        path = self.manifest.path_of(entry)
        _, array = self.image(entry)
        present = [int(v) for v in _values_present(array) if v != 0]
        if entry.role == "segment":
            return {f"S{entry.segment}": [(entry.segment, _mask(array, present, None))]}
        if entry.role == "labels" or entry.labels is not None:
            mapping = entry.labels or {}
            if entry.role != "labels":
                mapping = {entry.role: mapping.get(entry.role, ())} if entry.role in mapping else dict(mapping)
            known = {v for values in mapping.values() for v in values}
            unknown = [v for v in present if v not in known]
            if unknown:
                counts = {v: int(np.count_nonzero(array == v)) for v in unknown[:10]}
                raise InputError(
                    f"{path}: label value(s) {', '.join(f'{v} ({n} voxels)' for v, n in counts.items())} have no "
                    f"role (known: {json_mapping(mapping)}); give them one with --labels or in case.json "
                    "(e.g. \"labels\": {\"liver\": [1], \"tumour\": [2]})"
                )
            return {s: [(v, _mask(array, present, v)) for v in values if v in present] for s, values in mapping.items()}
        if entry.role == "tumour":
            return {"tumour": [(v, _mask(array, present, v)) for v in present]}
        if entry.role == "liver" and not present:
            raise InputError(f"{path}: the liver mask is empty (every voxel is 0)")
        if entry.role == "liver" and len(present) > 1:
            raise InputError(
                f"{path}: a liver mask with several label values ({', '.join(map(str, present[:10]))}): if it is a "
                "label image of several structures, say which value is which with --labels liver=1,tumour=2 "
                "or in case.json"
            )
        return {entry.role: [(present[0], _mask(array, present, None))] if present else []}


def _mask(array: np.ndarray, present: list[int], value: int | None) -> np.ndarray:
    """``array == value`` (``array != 0`` for None) as a boolean array.

    A mask file of 0 and 1 in one byte a voxel is its own boolean mask: a read-only view of
    the image's voxels rather than a new array (a CT grid's 80 million voxels cost a
    noticeable part of a second to allocate and fill, for each structure).
    """
    if array.dtype.itemsize == 1 and array.dtype.kind in "uib" and present == [1] and value in (None, 1):
        return array.view(np.bool_)
    return array != 0 if value is None else array == value


def _values_present(array: np.ndarray) -> np.ndarray:
    """The distinct values of a label array, ascending, without sorting the whole image
    (integers of a small range are marked in a table, a slab of slices at a time)."""
    if array.size == 0 or array.dtype.kind not in "uib":
        return np.unique(array)
    low, high = int(array.min()), int(array.max())
    if high - low <= 1:  # both are there: a mask
        return np.unique(np.array([low, high], dtype=array.dtype))
    if high - low > 65535:
        return np.unique(array)
    seen = np.zeros(high - low + 1, bool)
    slab = max(1, (1 << 24) // max(1, array[0].size))
    for start in range(0, len(array), slab):
        part = array[start:start + slab]
        seen[part if low == 0 else part.astype(np.int64) - low] = True
    return (np.flatnonzero(seen) + low).astype(array.dtype)


def _read_series(folder: Path) -> sitk.Image:
    """A folder of DICOM slices (one series) as a 3D image, slices sorted by position (GDCM)."""
    reader = sitk.ImageSeriesReader()
    series = reader.GetGDCMSeriesIDs(str(folder))
    if len(series) != 1:
        raise InputError(f"{folder}: expected one DICOM series in the folder, found {len(series)}")
    reader.SetFileNames(reader.GetGDCMSeriesFileNames(str(folder), series[0]))
    try:
        return reader.Execute()
    except RuntimeError as exc:
        raise InputError(f"{folder}: the DICOM series could not be read ({str(exc).strip()[-200:]})") from None


def json_mapping(mapping) -> str:
    return ", ".join(f"{k}={'/'.join(map(str, v))}" for k, v in mapping.items()) or "none"


def _components(mask: np.ndarray, image: sitk.Image, min_mm3: float) -> list[tuple[float, np.ndarray, tuple]]:
    """(volume mm3, centroid mm, (box, mask in the box)) of each 26-connected part of a tumour mask."""
    from scipy import ndimage

    # Labelled within the mask's box (a tumour is a small part of a CT's grid); the boxes
    # returned are in the whole image.
    outer = _bounding_box(mask)
    if outer is None:
        return []
    components, count = ndimage.label(mask[outer], structure=np.ones((3, 3, 3), bool))
    if count == 0:
        return []
    voxel_mm3 = float(np.prod(image.GetSpacing()))
    result = []
    for label, inner in enumerate(ndimage.find_objects(components), start=1):
        inside = components[inner] == label
        box = tuple(slice(o.start + i.start, o.start + i.stop) for o, i in zip(outer, inner))
        volume = np.count_nonzero(inside) * voxel_mm3
        if volume >= min_mm3:
            zyx = np.argwhere(inside) + [b.start for b in box]
            centroid = index_to_physical(image, zyx.mean(axis=0)[None, ::-1])[0]
            result.append((volume, centroid, (box, inside)))
    return result


def _order(tumours: list) -> list:
    """Tumours by decreasing volume, ties by centroid x, y, z (the documented numbering)."""
    return sorted(tumours, key=lambda t: (-round(t[0], 6), *np.round(t[1], 3)))


def case_from_manifest(manifest, *, name: str | None = None, min_region_ml: float = 0.001,
                       frame: str | None = None) -> Case:
    """Read the files of a :class:`liverplan.cases.layouts.Manifest` into a :class:`Case`.

    Label images of the liver, tumours and Couinaud segments are put on the first label
    image's grid (size, origin, spacing, direction): one on another grid is resampled with a
    warning, one entirely outside it refused (:func:`liverplan.cases.case.on_grid`); a liver mesh beside a liver label image must agree with
    it (volume within 5 %, centroids within 2 mm or a voxel), else the case is refused.
    """
    from ..kernels.geometry import centre_of_mass, enclosed_volume_mm3

    reader, min_mm3 = _Reader(manifest), min_region_ml * 1000.0
    ras = (frame or manifest.frame).upper() == "RAS"

    def mesh_of(path):
        # Mesh files in RAS are converted on reading; meshes made from label images are LPS already.
        mesh = read_mesh(path)
        return flip_frame(mesh) if ras else mesh

    files = manifest.files
    sources: dict[str, str] = {}
    reference, reference_path, structures, warnings = None, None, {}, []
    for entry in files:
        if entry.role not in ("labels", "segment") and (_is_mesh_file(entry.path) or entry.role == "cyst"):
            continue
        image, _ = reader.image(entry)
        path = str(manifest.path_of(entry))
        if reference is None:
            reference, reference_path = image, path
        elif (warning := reader.onto(entry, reference)) is not None:
            warnings.append(warning)
        for structure, items in reader.structures(entry).items():
            structures.setdefault(structure, []).extend((path, v, m) for v, m in items)
        # The names earlier plan files record their inputs under ("labels": the first label image).
        labels_key = "labels" if "labels" not in sources else f"labels:{Path(path).name}"
        key = {"liver": "liver_label", "tumour": f"tumour:{Path(path).name}", "segment": f"segment:{Path(path).name}",
               "labels": labels_key}
        sources[key.get(entry.role, entry.role)] = path
    tumours = []
    for _, _, mask in structures.get("tumour", []):
        tumours += [(v, c, m) for v, c, m in _components(mask, reference, min_mm3)]
    for entry in files:
        if entry.role == "tumour" and _is_mesh_file(entry.path):
            path = manifest.path_of(entry)
            found = split_regions(mesh_of(path), min_volume_mm3=min_mm3)
            if not found:
                raise InputError(f"{path}: the tumour mesh encloses no volume (is it closed?)")
            tumours += [(enclosed_volume_mm3(t), centre_of_mass(t), t) for t in found]
            sources[f"tumour:{path.name}"] = str(path)
    tumours = _order(tumours)
    if len(tumours) > 253:
        raise InputError(f"{len(tumours)} tumours: at most 253 are supported (check the tumour masks for noise)")
    label = segments = tumour_label = None
    if reference is not None:
        array = np.zeros(sitk.GetArrayViewFromImage(reference).shape, np.uint8)
        couinaud = [(s, m) for s in structures if s.startswith("S") for _, _, m in structures[s]]
        # copyto(where=) writes in one pass; array[mask] = value first lists the mask's voxels.
        for _, _, mask in structures.get("liver", []):
            np.copyto(array, LIVER_VALUE, where=mask)
        if couinaud:
            segment_array = np.zeros_like(array)
            for structure, mask in couinaud:
                np.copyto(segment_array, int(structure[1:]), where=mask)
            if not structures.get("liver"):
                np.copyto(array, LIVER_VALUE, where=segment_array > 0)
            segments = sitk.GetImageFromArray(segment_array)
            segments.CopyInformation(reference)
        if structures.get("liver") or couinaud:
            _check_inside(tumours, array)  # liver voxels are the non-zero ones (unsigned)
        for index, (_, _, mask) in enumerate(tumours):
            if isinstance(mask, tuple):  # a labelled part: (box, mask in the box)
                array[mask[0]][mask[1]] = FIRST_TUMOUR_VALUE + index
        label = sitk.GetImageFromArray(array)
        label.CopyInformation(reference)
        if not structures.get("liver") and not couinaud:
            # Tumour or vessel masks beside a liver mesh: the label only gives their meshes.
            tumour_label, label = label, None
    liver_meshes = [e for e in files if e.role == "liver" and _is_mesh_file(e.path)]
    if liver_meshes:
        path = manifest.path_of(liver_meshes[0])
        liver = drop_small_regions(mesh_of(path), min_volume_mm3=min_mm3)
        sources["liver"] = str(path)
        if label is not None:
            _check_agreement(liver, label, path, reference_path)
    elif label is not None:
        # The label holds only the liver and its tumours: its box is theirs.
        liver = _label_mesh(label, [LIVER_VALUE, *range(FIRST_TUMOUR_VALUE, FIRST_TUMOUR_VALUE + len(tumours))],
                            reference_path, box=_bounding_box(array))
    else:
        raise InputError(f"{manifest.folder}: no liver (mesh, mask or label) in the case")
    voxels = label if label is not None else tumour_label
    tumour_meshes = [
        t[2] if not isinstance(t[2], tuple) else _label_mesh(voxels, FIRST_TUMOUR_VALUE + i, reference_path, box=t[2][0])
        for i, t in enumerate(tumours)
    ]
    vessels = {}
    for entry in files:
        if entry.role in ("portal", "hepatic", "vessels") and _is_mesh_file(entry.path):
            vessels[entry.role] = mesh_of(manifest.path_of(entry))
            sources[entry.role] = str(manifest.path_of(entry))
    for role in ("portal", "hepatic", "vessels"):
        found = structures.get(role, [])
        if not found or role in vessels:
            continue
        union = found[0][2]
        for _, _, mask in found[1:]:
            union = union | mask
        box = _bounding_box(union)
        if box is None:
            log.warning("%s: the %s mask is empty: the case has no %s vessels", found[0][0], role, role)
            continue
        # Only the mask's box becomes an image (a vessel tree is a small part of a CT's grid).
        vessel = sitk.GetImageFromArray(union[box].astype(np.uint8))
        vessel.CopyInformation(_cropped(reference, box))
        vessels[role] = _label_mesh(vessel, 1, found[0][0])
    case = Case(name or Path(manifest.folder).name, liver, tumour_meshes, vessels, liver_label=label, sources=sources,
                segments=segments, warnings=tuple(warnings))
    # Every case read from files is oriented and checked here, the one door they all pass.
    return checked_case(case)


def _check_inside(tumours, liver: np.ndarray) -> None:
    """Refuse a tumour mask that neither overlaps nor touches the liver mask (another organ's, or misplaced).

    ``liver``: (z, y, x) array, non-zero in the liver (a mask, or the label array itself).
    """
    for number, (volume, centroid, mask) in enumerate(tumours, start=1):
        if not isinstance(mask, tuple):
            continue
        box = tuple(slice(max(b.start - 1, 0), b.stop + 1) for b in mask[0])
        if not liver[box].any():
            where = ", ".join(f"{x:.1f}" for x in centroid)
            raise InputError(
                f"tumour {number} ({volume / 1000:.2f} ml at {where} mm) lies outside the liver mask: "
                "is it on the liver's image, and a liver tumour?"
            )


def _check_agreement(mesh: vtkPolyData, label: sitk.Image, mesh_path, label_path) -> None:
    """Refuse a liver mesh and a liver label of the same case that do not describe one liver."""
    from ..kernels.geometry import centre_of_mass, enclosed_volume_mm3

    array = sitk.GetArrayViewFromImage(label) > 0
    spacing = np.asarray(label.GetSpacing())
    voxel_mm3 = float(np.prod(spacing))
    label_mm3 = np.count_nonzero(array) * voxel_mm3
    zyx = np.argwhere(array)
    label_centre = index_to_physical(label, zyx.mean(axis=0)[None, ::-1])[0]
    mesh_mm3, mesh_centre = enclosed_volume_mm3(mesh), centre_of_mass(mesh)
    offset = float(np.linalg.norm(label_centre - mesh_centre))
    if abs(label_mm3 - mesh_mm3) > 0.05 * mesh_mm3 or offset > max(2.0, float(np.linalg.norm(spacing))):
        raise InputError(
            f"the liver mesh {Path(mesh_path).name} ({mesh_mm3 / 1000:.1f} ml) and the liver label "
            f"{Path(label_path).name} ({label_mm3 / 1000:.1f} ml, centres {offset:.1f} mm apart) do not describe "
            "the same liver: keep one of them, or name the one to use in case.json"
        )


#: A label surface estimated above this many triangles is made on a coarser grid (a CT's
#: 0.75 mm liver gives about 560,000; liver-case-a's own liver mesh has 20,000).
MAX_LABEL_TRIANGLES = 300_000
#: The coarser grid's voxel edge (mm): blocks of whole voxels, about this long per axis.
COARSE_VOXEL_MM = 2.0
#: The coarse surface is kept only if its volume is within this fraction of the voxels'.
COARSE_VOLUME_TOLERANCE = 0.01


def _bounding_box(mask: np.ndarray) -> tuple[slice, ...] | None:
    """The (z, y, x) slices of a mask's non-zero voxels, grown by one voxel; None when empty."""
    z = np.flatnonzero(mask.any(axis=(1, 2)))
    if not len(z):
        return None
    plane = mask[z[0]:z[-1] + 1].any(axis=0)  # the other axes from the used slices only
    used = [z, np.flatnonzero(plane.any(axis=1)), np.flatnonzero(plane.any(axis=0))]
    return tuple(slice(max(int(u[0]) - 1, 0), min(int(u[-1]) + 2, n)) for u, n in zip(used, mask.shape))


def _cropped(image: sitk.Image, box) -> sitk.Image:
    """The part of an image in (z, y, x) slices, at its own place in physical space."""
    z, y, x = box
    return image[x.start:x.stop, y.start:y.stop, z.start:z.stop]


def _coarse_label(mask: np.ndarray, image: sitk.Image, factors: np.ndarray) -> sitk.Image:
    """The mask on blocks of ``factors`` (x, y, z) voxels: 1 where at least half a block is set."""
    f = factors[::-1]  # z, y, x
    padded = np.pad(mask, [(0, (-n) % k) for n, k in zip(mask.shape, f)])
    blocks = padded.reshape(padded.shape[0] // f[0], f[0], padded.shape[1] // f[1], f[1], padded.shape[2] // f[2], f[2])
    coarse = sitk.GetImageFromArray((blocks.mean(axis=(1, 3, 5), dtype=np.float32) >= 0.5).astype(np.uint8))
    spacing = np.asarray(image.GetSpacing())
    direction = np.asarray(image.GetDirection()).reshape(3, 3)
    coarse.SetSpacing([float(v) for v in spacing * factors])
    coarse.SetDirection(image.GetDirection())
    # A block's centre is (factor - 1) / 2 voxels from its first voxel's.
    coarse.SetOrigin([float(v) for v in np.asarray(image.GetOrigin()) + direction @ (spacing * (factors - 1) / 2.0)])
    return coarse


def _is_in(array: np.ndarray, values: np.ndarray) -> np.ndarray:
    """``np.isin(array, values)`` by comparisons: isin's table method makes an int64 copy of
    the whole array (8 bytes a voxel) for a uint8 label image."""
    values = np.unique(values)
    if len(values) and np.issubdtype(values.dtype, np.integer) and values[-1] - values[0] == len(values) - 1:
        if array.dtype.kind == "u" and values[0] == 1 and array.size and values[-1] >= array.max():
            return array != 0  # every non-zero value: one pass, one new array
        return (array >= values[0]) & (array <= values[-1])  # a run of values
    if len(values) <= 8:
        found = np.zeros(array.shape, bool)
        for value in values:
            found |= array == value
        return found
    return np.isin(array, values)


def _boundary_faces(mask: np.ndarray) -> int:
    """Voxel faces between a set and an unset voxel: ``sum(count_nonzero(diff(mask, axis)))``,
    a slab of slices at a time (no temporary array of the mask's size)."""
    total, step = 0, max(1, (1 << 22) // max(1, mask[0].size))
    for first in range(0, len(mask), step):
        slab, core = mask[first:first + step + 1], mask[first:first + step]  # one slice more for z
        total += int(np.count_nonzero(slab[1:] != slab[:-1]))
        total += int(np.count_nonzero(core[:, 1:] != core[:, :-1])) + int(np.count_nonzero(core[:, :, 1:] != core[:, :, :-1]))
    return total


def _label_mesh(image: sitk.Image, values, path, *, box=None) -> vtkPolyData:
    """The surface of a label's voxels (:func:`surface_from_label`), made on the label's box.

    ``box`` ((z, y, x) slices holding every voxel of ``values``) spares the scan of the whole
    image. A surface that would have more than :data:`MAX_LABEL_TRIANGLES` triangles (fine
    voxels of a large organ) is made on blocks of about :data:`COARSE_VOXEL_MM` instead, and
    kept when its enclosed volume is within :data:`COARSE_VOLUME_TOLERANCE` of the voxels'
    (else the fine surface is made): the same surface within about a voxel, several times
    fewer triangles for every distance and render that follows.
    """
    from ..kernels.geometry import enclosed_volume_mm3

    values = np.atleast_1d(np.asarray(values))
    array = sitk.GetArrayViewFromImage(image)
    if box is None:
        box = _bounding_box(_is_in(array, values))
    else:
        box = tuple(slice(max(b.start - 1, 0), min(b.stop + 1, n)) for b, n in zip(box, array.shape))
    try:
        if box is None:
            return surface_from_label(image, values)  # refuses the empty label
        part = _cropped(image, box)
        spacing = np.asarray(image.GetSpacing())
        factors = np.maximum(1, np.round(COARSE_VOXEL_MM / spacing)).astype(np.int64)
        # Blocks on the image's own grid (from voxel 0), whatever the box: the aligned box
        # holds the box at its end, so one mask serves both (a view of the box's part).
        start = [b.start - b.start % f for b, f in zip(box, factors[::-1])]
        aligned = tuple(slice(a, b.stop) for a, b in zip(start, box))
        aligned_mask = _is_in(array[aligned], values)
        mask = aligned_mask[tuple(slice(b.start - a, None) for a, b in zip(start, box))]
        # Discrete flying edges puts about two triangles on each voxel face of the boundary.
        faces = _boundary_faces(mask)
        if 2 * faces > MAX_LABEL_TRIANGLES and np.prod(factors) > 1:
            blocks = _coarse_label(aligned_mask, _cropped(image, aligned), factors)
            voxels_mm3 = np.count_nonzero(mask) * float(np.prod(spacing))
            if sitk.GetArrayViewFromImage(blocks).any():
                coarse = surface_from_label(blocks, 1)
                error = abs(enclosed_volume_mm3(coarse) - voxels_mm3) / voxels_mm3
            else:
                error = 1.0  # thinner than half a block everywhere
            if error <= COARSE_VOLUME_TOLERANCE:
                log.info("%s: surface made on %s voxel blocks (%d triangles, volume within %.2f %%)", path,
                         "x".join(map(str, factors)), coarse.GetNumberOfPolys(), 100.0 * error)
                return coarse
            log.info("%s: the coarse surface's volume is %.2f %% off: the fine one is made", path, 100.0 * error)
        return surface_from_label(part, values)
    except InputError as exc:
        raise InputError(f"{path}: {exc}") from None


# ----------------------------------------------------------------------------- DICOM SEG


def _highdicom():
    try:
        import highdicom
        import pydicom
    except ImportError:
        raise InputError("DICOM SEG files need highdicom: pip install 'liverplan[dicom]'") from None
    return highdicom, pydicom


def _segments(dataset) -> dict[int, str]:
    """Segment number -> structure (None when neither code nor label says one)."""
    from .names import structure_of_label

    found = {}
    for item in dataset.SegmentSequence:
        number = int(item.SegmentNumber)
        label = str(getattr(item, "SegmentLabel", ""))
        structure = None
        for code in getattr(item, "SegmentedPropertyTypeCodeSequence", []):
            structure = STRUCTURE_CODES.get(str(code.CodeValue))
        if structure is None:
            structure = structure_of_label(label)
            if structure == "?":
                raise InputError(f"segment {number} {label!r} matches several structures: rename it")
        found[number] = (structure, label)
    return found


def dicom_seg_labels(path) -> dict[str, tuple[int, ...]] | None:
    """Structure -> segment numbers of a DICOM SEG file; None when the file is no SEG.

    Segments of no known structure are left out (logged).
    """
    _, pydicom = _highdicom()
    try:
        dataset = pydicom.dcmread(str(path), stop_before_pixels=True)
    except Exception as exc:  # noqa: BLE001 - pydicom raises many kinds on a broken file
        raise InputError(f"{path}: not a readable DICOM file ({type(exc).__name__}: {exc})") from None
    if str(getattr(dataset, "SOPClassUID", "")) != SEG_SOP_CLASS:
        return None
    mapping: dict[str, list[int]] = {}
    for number, (structure, label) in _segments(dataset).items():
        if structure is None:
            log.info("%s: segment %d %r is no liver structure: left out", path, number, label)
            continue
        mapping.setdefault(structure, []).append(number)
    if not mapping:
        raise InputError(f"{Path(path).name}: no segment of the DICOM SEG is a liver structure")
    return {k: tuple(v) for k, v in mapping.items()}


def read_dicom_seg(path) -> sitk.Image:
    """The liver-structure segments of a DICOM SEG as one label image (value = segment number).

    Returns
    -------
    SimpleITK.Image of UInt16 in LPS millimetres (the DICOM patient frame); origin,
    spacing and direction from the SEG's plane positions and orientation, slices along
    the cross product of row and column directions. The grid covers the frames the SEG
    stores (writers often leave out empty ones): it may be a part of the source CT's grid.

    Raises
    ------
    InputError
        Not a SEG, overlapping segments, or frames that do not make a regular volume.
    """
    highdicom, _ = _highdicom()
    mapping = dicom_seg_labels(path)
    if mapping is None:
        raise InputError(f"{path}: not a DICOM Segmentation object")
    numbers = sorted(n for values in mapping.values() for n in values)
    try:
        seg = highdicom.seg.segread(str(path))
        volume = seg.get_volume(segment_numbers=numbers, combine_segments=True, relabel=False)
    except (ValueError, RuntimeError, KeyError, AttributeError) as exc:
        raise InputError(f"{path}: the DICOM SEG does not make one label volume ({exc})") from None
    array = np.asarray(volume.array)
    affine = np.asarray(volume.affine, dtype=np.float64)
    # highdicom's affine maps (slice, row, column) indices; SimpleITK's (i, j, k) = (column, row, slice).
    matrix = affine[:3, [2, 1, 0]].copy()
    origin = affine[:3, 3].copy()
    spacing = np.linalg.norm(matrix, axis=0)
    if np.any(spacing <= 0):
        raise InputError(f"{path}: the DICOM SEG has a zero voxel size")
    if np.linalg.det(matrix) < 0:
        # Slices along row x column (a right-handed grid, as CT series are read), whatever
        # order the frames were stored in; the voxels stay where they are.
        array = array[::-1]
        origin = origin + matrix[:, 2] * (array.shape[0] - 1)
        matrix[:, 2] = -matrix[:, 2]
    image = sitk.GetImageFromArray(array.astype(np.uint16))
    image.SetSpacing(tuple(float(s) for s in spacing))
    image.SetOrigin(tuple(float(x) for x in origin))
    image.SetDirection(tuple(float(x) for x in (matrix / spacing).ravel()))
    return image
