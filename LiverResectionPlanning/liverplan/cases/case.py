"""One patient: liver, tumours, vessels, as meshes and (optionally) labelmaps.

Label convention of every labelmap liverplan makes or expects (``Case.labelmap``):
0 background, 1 parenchyma (:data:`LIVER_VALUE`), ``2 + i`` tumour ``i``
(:data:`FIRST_TUMOUR_VALUE` + i). Tumour voxels are liver voxels too (the total liver
volume holds the tumours); they are resected with the tumour.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import SimpleITK as sitk
from vtkmodules.vtkCommonDataModel import vtkPolyData

from ..errors import InputError

__all__ = ["Case", "LIVER_VALUE", "FIRST_TUMOUR_VALUE", "checked_case", "on_grid", "tumour_values", "MIN_LIVER_VOXELS"]

LIVER_VALUE = 1
FIRST_TUMOUR_VALUE = 2


@dataclass(frozen=True)
class Case:
    """A patient case in one world frame (millimetres, LPS for images).

    Attributes
    ----------
    name : str
    liver : vtkPolyData
        Closed liver surface.
    tumours : list of vtkPolyData
        Closed tumour surfaces (may be empty).
    vessels : dict of str -> vtkPolyData
        Vessel surfaces by name ("portal", "hepatic").
    liver_label : SimpleITK.Image or None
        Label image with the convention of this module (0 / 1 / 2 + i), when given.
    tumour_label : SimpleITK.Image or None
        A separate tumour label image (0 / 1 / 2 ...) on the liver_label grid, when given
        as its own file; merged by :meth:`labelmap`.
    sources : dict of str -> str
        Structure name -> file it was read from (for the plan's input identity).
    truth : dict or None
        Analytic ground truth of phantoms (volumes in ml, centres and radii in mm).
    segments : SimpleITK.Image or None
        Couinaud segments (UInt8: 0 outside, n in segment S<n>, 1..8) when the case has
        them (:mod:`liverplan.cases.layouts`); the territories of anatomical plans.
    warnings : tuple of str
        What reading changed or found doubtful (a reoriented mesh, a resampled image, a
        tumour partly outside the liver); every plan of the case repeats them.
    """

    name: str
    liver: vtkPolyData
    tumours: list = field(default_factory=list)
    vessels: dict = field(default_factory=dict)
    liver_label: sitk.Image | None = None
    tumour_label: sitk.Image | None = None
    sources: dict = field(default_factory=dict)
    truth: dict[str, Any] | None = None
    segments: sitk.Image | None = None
    warnings: tuple = ()

    def input_warnings(self, label: sitk.Image) -> tuple[str, ...]:
        """The case's warnings and those of the voxel grid ``label`` a plan is measured on.

        Voxels too coarse for the structures (fewer than :data:`MIN_LIVER_VOXELS` liver
        voxels, or a voxel edge above a tumour's equivalent-sphere radius) make volumes and
        margins unreliable: a warning says which spacing to use.
        """
        from ..kernels.geometry import enclosed_volume_mm3

        warnings = list(self.warnings)
        spacing = float(max(label.GetSpacing()))
        liver_voxels = int(np.count_nonzero(sitk.GetArrayViewFromImage(label)))
        if liver_voxels < MIN_LIVER_VOXELS:
            warnings.append(
                f"only {liver_voxels} liver voxels at {spacing:g} mm: volumes and margins are too coarse; "
                f"use a smaller --spacing (the liver needs at least {MIN_LIVER_VOXELS} voxels)"
            )
        for index, tumour in enumerate(self.tumours):
            radius = float(np.cbrt(3.0 * enclosed_volume_mm3(tumour) / (4.0 * np.pi)))
            if spacing > radius:
                warnings.append(
                    f"the {spacing:g} mm voxels are larger than tumour {index + 1}'s radius ({radius:.1f} mm): its "
                    f"volume and margin are unreliable; use --spacing {max(radius / 4.0, 0.1):.2g} or smaller"
                )
        return tuple(warnings)

    def labelmap(self, spacing_mm=None, *, margin_mm: float = 3.0) -> sitk.Image:
        """The case's label image (0 background, 1 parenchyma, 2 + i tumour i).

        Parameters
        ----------
        spacing_mm : float or (3,) floats, optional
            Voxel size for voxelising the meshes. When None, the case's own labelmap is
            used if it has one, else 1 mm.
        margin_mm : float
            Empty border around the liver when voxelising.

        Returns
        -------
        SimpleITK.Image of UInt8 (LPS physical space).
        """
        from ..kernels.geometry import grid_around, label_from_surface, physical_to_index, points_of

        if spacing_mm is None and self.liver_label is not None:
            label = sitk.Cast(self.liver_label, sitk.sitkUInt8)
            if self.tumour_label is not None:
                label = _merge_tumour_label(label, self.tumour_label)
            return label
        spacing = 1.0 if spacing_mm is None else spacing_mm
        _check_grid_memory(points_of(self.liver), spacing, margin_mm)
        reference = grid_around(points_of(self.liver), spacing, margin_mm=margin_mm)
        label = label_from_surface(self.liver, reference, value=LIVER_VALUE)
        array = sitk.GetArrayFromImage(label)
        size = np.array(reference.GetSize())
        for index, tumour in enumerate(self.tumours):
            # Each tumour on the part of the grid around it (voxel centres inside, as on the
            # whole grid), not on a whole-grid image of its own.
            ijk = physical_to_index(reference, points_of(tumour))
            low = np.clip(np.floor(ijk.min(axis=0)).astype(np.int64) - 1, 0, size)
            high = np.clip(np.ceil(ijk.max(axis=0)).astype(np.int64) + 2, low, size)
            if np.any(high <= low):
                continue  # outside the grid: no voxel
            part = reference[int(low[0]):int(high[0]), int(low[1]):int(high[1]), int(low[2]):int(high[2])]
            # GetArrayFromImage (a copy): a view would outlive the temporary image.
            inside = sitk.GetArrayFromImage(label_from_surface(tumour, part, value=1)) > 0
            box = array[low[2]:high[2], low[1]:high[1], low[0]:high[0]]
            box[inside] = FIRST_TUMOUR_VALUE + index
        result = sitk.GetImageFromArray(array)
        result.CopyInformation(reference)
        return result


def _merge_tumour_label(liver: sitk.Image, tumour: sitk.Image) -> sitk.Image:
    tumour, _ = on_grid(tumour, liver, "the tumour label image")
    array = sitk.GetArrayFromImage(liver)
    tumour_array = sitk.GetArrayViewFromImage(tumour)
    for index, value in enumerate(tumour_values(tumour_array, "the tumour label image")):
        array[tumour_array == value] = FIRST_TUMOUR_VALUE + index
    merged = sitk.GetImageFromArray(array)
    merged.CopyInformation(liver)
    return merged


#: Fewer liver voxels than this make volumes and margins too coarse (a plan warning).
MIN_LIVER_VOXELS = 1000
#: A tumour surface may stick out of the liver surface by this much without a warning
#: (segmentations of neighbouring structures disagree by about a voxel), in mm.
PROTRUSION_TOLERANCE_MM = 2.0
#: Label values 2 .. 255 of a UInt8 labelmap are tumours.
MAX_TUMOURS = 255 - FIRST_TUMOUR_VALUE + 1


def _check_grid_memory(points: np.ndarray, spacing_mm, margin_mm: float) -> None:
    from ..kernels.validation import BYTES_PER_VOXEL, check_memory

    spacing = np.broadcast_to(np.asarray(spacing_mm, dtype=np.float64), (3,))
    if not (np.all(np.isfinite(spacing)) and np.all(spacing > 0)):
        raise InputError(f"the voxel spacing must be positive and finite, got {spacing_mm}")
    voxels = float(np.prod(np.ptp(points, axis=0) / spacing + 2.0 * margin_mm / spacing + 2.0))
    check_memory(voxels * BYTES_PER_VOXEL, f"voxelising the liver at {np.max(spacing):g} mm ({voxels:.3g} voxels)",
                 "choose a larger --spacing (1 mm is the default; 0.5 mm is fine for most livers)")


def _same_grid(image: sitk.Image, reference: sitk.Image) -> bool:
    return image.GetSize() == reference.GetSize() and np.allclose(
        image.GetOrigin() + image.GetSpacing() + image.GetDirection(),
        reference.GetOrigin() + reference.GetSpacing() + reference.GetDirection(),
        atol=1e-4,
    )


def on_grid(image: sitk.Image, reference: sitk.Image, name: str) -> tuple[sitk.Image, str | None]:
    """``image`` on the grid of ``reference`` (size, origin, spacing and direction).

    A label image on another grid is resampled (nearest neighbour, in physical space) and
    a warning says so; one that lies entirely outside the reference grid is refused.

    Returns
    -------
    (image, warning or None)
    """
    if _same_grid(image, reference):
        return image, None
    values = sitk.GetArrayViewFromImage(image)
    resampled = sitk.Resample(image, reference, sitk.Transform(), sitk.sitkNearestNeighbor, 0, image.GetPixelID())
    if np.any(values != 0) and not np.any(sitk.GetArrayViewFromImage(resampled) != 0):
        raise InputError(
            f"{name} lies entirely outside the liver image once placed by its own geometry (size "
            f"{image.GetSize()}, spacing {np.round(image.GetSpacing(), 4).tolist()}, origin "
            f"{np.round(image.GetOrigin(), 2).tolist()}; the liver image: {reference.GetSize()}, "
            f"{np.round(reference.GetSpacing(), 4).tolist()}, {np.round(reference.GetOrigin(), 2).tolist()}): "
            "both must be in the same physical space"
        )
    warning = (
        f"{name} is on another grid than the liver image (size {image.GetSize()}, spacing "
        f"{np.round(image.GetSpacing(), 4).tolist()}, origin {np.round(image.GetOrigin(), 2).tolist()}): "
        "it was resampled onto the liver image's grid (nearest neighbour)"
    )
    return resampled, warning


def tumour_values(array: np.ndarray, name: str) -> list:
    """The distinct non-zero values of a tumour label array, each one tumour.

    Raises
    ------
    InputError
        Non-integer values (a probability map, not a label image) or more labels than a
        labelmap holds.
    """
    values = np.unique(array[array != 0])
    if values.dtype.kind == "f" and not np.all(np.isfinite(values) & (values == np.round(values))):
        raise InputError(
            f"{name} holds non-integer values ({values.min():g} .. {values.max():g}): it is not a label image "
            "(a probability map?); threshold it into a label image first"
        )
    if len(values) > MAX_TUMOURS:
        raise InputError(
            f"{name} holds {len(values)} distinct labels; at most {MAX_TUMOURS} tumours fit a labelmap: "
            "is it a label image? (an intensity image or a probability map must be thresholded first)"
        )
    return list(values)


def checked_case(case: Case) -> Case:
    """The case with every closed mesh oriented outward, or a refusal saying why.

    Checks (issue "nothing silently wrong"): each surface gets one outward orientation
    (repaired with a warning when the fix is unambiguous); the liver must not overlap
    itself; every tumour must lie in the liver (partly outside: a warning); every vessel
    must reach into it.

    Raises
    ------
    InputError
    """
    from dataclasses import replace

    from ..kernels.geometry import enclosed_volume_mm3
    from ..kernels.validation import inside_fraction, orient_outward, self_overlap_mm3

    def file_of(key: str, default: str) -> str:
        source = case.sources.get(key)
        return f"{default} ({source.rsplit('/', 1)[-1]})" if source else default

    warnings = list(case.warnings)
    liver, found = orient_outward(case.liver, file_of("liver", "the liver surface"))
    warnings += found
    tumours = []
    for index, tumour in enumerate(case.tumours):
        oriented, found = orient_outward(tumour, f"tumour {index + 1}")
        tumours.append(oriented)
        warnings += found
    vessels = {}
    for role, vessel in case.vessels.items():
        vessels[role], found = orient_outward(vessel, file_of(role, f"the {role} vessels"))
        warnings += found
    overlap_mm3, voxel_mm = self_overlap_mm3(liver)
    total_mm3 = enclosed_volume_mm3(liver)
    if overlap_mm3 > max(0.01 * total_mm3, 20.0 * voxel_mm**3):
        raise InputError(
            f"{file_of('liver', 'the liver surface')} overlaps itself: about {overlap_mm3 / 1000:.1f} ml "
            f"of {total_mm3 / 1000:.1f} ml is enclosed twice (two overlapping copies, or a surface folded "
            "through itself); keep one copy or repair the mesh"
        )
    for index, tumour in enumerate(tumours):
        sample = _sample(tumour)
        if inside_fraction(liver, sample) == 0.0:
            raise InputError(
                f"tumour {index + 1} lies entirely outside the liver surface: check that the tumour and liver "
                "files belong to the same case and frame (--mesh-frame)"
            )
        share = inside_fraction(liver, sample, tolerance_mm=PROTRUSION_TOLERANCE_MM)
        if share < 0.99:
            warnings.append(
                f"tumour {index + 1}: {100.0 * (1.0 - share):.0f} % of its surface lies more than "
                f"{PROTRUSION_TOLERANCE_MM:g} mm outside the liver surface (the part outside is counted as liver): "
                "check the segmentation"
            )
    for role, vessel in vessels.items():
        if inside_fraction(liver, _sample(vessel)) == 0.0:
            raise InputError(
                f"{file_of(role, f'the {role} vessels')} lie entirely outside the liver surface: check that the "
                "files belong to the same case and frame (--mesh-frame)"
            )
    return replace(case, liver=liver, tumours=tumours, vessels=vessels, warnings=tuple(dict.fromkeys(warnings)))


def _sample(mesh, *, step_mm: float = 2.0, count: int = 1500) -> np.ndarray:
    """Points along the mesh's edges, at most ``step_mm`` apart (a straight vessel's
    vertices can all lie outside the liver it crosses), thinned to about ``count``."""
    from ..kernels.geometry import points_of, triangles_of

    points, triangles = points_of(mesh), triangles_of(mesh)
    if len(triangles) == 0:
        return points
    pairs = np.sort(triangles[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2).astype(np.int64), axis=1)
    # One integer per edge: a 1-D unique (rows in the same order as a unique of the pairs).
    keys = np.unique(pairs[:, 0] * np.int64(len(points)) + pairs[:, 1])
    edges = np.stack([keys // len(points), keys % len(points)], axis=1)
    start, end = points[edges[:, 0]], points[edges[:, 1]]
    pieces = np.minimum(np.ceil(np.linalg.norm(end - start, axis=1) / step_mm).astype(np.int64), 1000)
    pieces = np.maximum(pieces, 1)
    edge = np.repeat(np.arange(len(edges)), pieces)
    first = np.repeat(np.cumsum(pieces) - pieces, pieces)
    fraction = ((np.arange(len(edge)) - first) / pieces[edge])[:, None]
    samples = start[edge] + fraction * (end[edge] - start[edge])
    return samples[:: max(1, len(samples) // count)]
