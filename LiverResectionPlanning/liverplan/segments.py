"""Vascular territories and anatomical (segment-based) resection plans (METHOD.md section 7).

A vascular territory is the parenchyma fed by one vessel branch: every parenchyma voxel
takes the label of the nearest labelled vessel point (nearest-branch classification of
the portal tree, e.g. one branch per Couinaud segment). An anatomical plan (AR) removes
every territory holding tumour (or within a margin of it), and reports the same
:class:`~liverplan.volumetry.Volumetry` and :class:`~liverplan.margins.Margin` results as
a parenchyma-sparing plan (PSR), so both compare field by field (:mod:`liverplan.study`).

Frames: every point is in millimetres in the images' physical space (LPS).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
import SimpleITK as sitk
from scipy.spatial import cKDTree

from .case import FIRST_TUMOUR_VALUE, LIVER_VALUE
from .errors import InputError
from .geometry import as_points, index_to_physical

__all__ = ["Territories", "vascular_territories", "branches_from_label"]


@dataclass(frozen=True)
class Territories:
    """Vascular territories of a liver.

    Attributes
    ----------
    labelmap : SimpleITK.Image
        UInt8 image on the liver label's grid: 0 outside the parenchyma, else the value
        of the territory (``values[i]`` for ``names[i]``).
    names : tuple of str
        Territory names, in the order of the branches given.
    values : tuple of int
        Label value of each territory in ``labelmap``.
    volumes_ml : dict of str -> float
        Volume of each territory (voxel count times voxel volume), in millilitres.
    liver_label : SimpleITK.Image
        The liver label image the territories were computed from (0 / 1 / 2 + i).
    """

    labelmap: sitk.Image
    names: tuple[str, ...]
    values: tuple[int, ...]
    volumes_ml: dict[str, float]
    liver_label: sitk.Image = field(repr=False)

    def value_of(self, name) -> int:
        """Label value of a territory given by name (or by its number)."""
        key = str(name)
        if key not in self.names:
            raise InputError(f"no territory named {key!r} (territories: {', '.join(self.names)})")
        return self.values[self.names.index(key)]

    def mask(self, names) -> np.ndarray:
        """Boolean (z, y, x) array of the voxels of one or several territories."""
        names = [names] if isinstance(names, str | int) else list(names)
        values = [self.value_of(n) for n in names]
        return np.isin(sitk.GetArrayViewFromImage(self.labelmap), values)

    @property
    def total_ml(self) -> float:
        return float(sum(self.volumes_ml.values()))


def _voxel_ml(image: sitk.Image) -> float:
    return float(np.prod(image.GetSpacing())) / 1000.0


def branches_from_label(vessels: sitk.Image) -> dict[int, np.ndarray]:
    """Branch points of a labelled vessel image: value -> (n, 3) physical voxel centres (mm).

    Every voxel of value k > 0 is a point of branch k (e.g. portal centreline or vessel
    voxels labelled by the Couinaud segment they feed).
    """
    array = sitk.GetArrayViewFromImage(vessels)
    if array.ndim != 3:
        raise InputError("the vessel label image must be 3D")
    values = np.unique(array)
    values = values[values > 0]
    if len(values) == 0:
        raise InputError("the vessel label image has no labelled voxel: label each branch with its territory")
    zyx = np.argwhere(array > 0)
    labels = array[tuple(zyx.T)]
    points = index_to_physical(vessels, zyx[:, ::-1].astype(np.float64))
    return {int(v): points[labels == v] for v in values}


def _branch_table(branches) -> tuple[tuple[str, ...], tuple[int, ...], np.ndarray, np.ndarray]:
    """Names, label values, stacked points (m, 3) and the territory index of each point."""
    if isinstance(branches, sitk.Image):
        branches = branches_from_label(branches)
    if not isinstance(branches, Mapping) or len(branches) == 0:
        raise InputError(
            "branches: expected a mapping name/number -> (n, 3) points, or a labelled vessel image"
        )
    keys = list(branches)
    if len({str(k) for k in keys}) != len(keys):
        raise InputError("branches: two branches have the same name")
    numbered = all(isinstance(k, int | np.integer) and not isinstance(k, bool) for k in keys)
    if numbered and all(1 <= int(k) <= 255 for k in keys):
        # Numbered branches (e.g. Couinaud segments 1..8) keep their numbers as label values.
        values = tuple(int(k) for k in keys)
    elif len(keys) <= 255:
        values = tuple(range(1, len(keys) + 1))
    else:
        raise InputError(f"at most 255 territories, got {len(keys)}")
    points = [as_points(branches[k], f"branch {k}") for k in keys]
    owner = np.repeat(np.arange(len(keys)), [len(p) for p in points])
    return tuple(str(k) for k in keys), values, np.concatenate(points), owner


def vascular_territories(liver_label: sitk.Image, branches, *, workers: int = 1) -> Territories:
    """Split the parenchyma into vascular territories by nearest branch point.

    Parameters
    ----------
    liver_label : SimpleITK.Image
        Label image; every voxel of value >= 1 is parenchyma (tumour voxels included, so
        the territories partition the whole liver, METHOD.md section 5).
    branches : mapping or SimpleITK.Image
        Either name/number -> (n, 3) points in mm (physical space, LPS), e.g. portal
        centreline points per Couinaud segment; or a labelled vessel image (value k > 0:
        a point of territory k; any grid, read in its physical space).
    workers : int
        Threads of the KD-tree query (-1: all cores).

    Returns
    -------
    Territories
        Every parenchyma voxel centre gets the territory of the nearest branch point
        (Euclidean, scipy.spatial.cKDTree); equidistant points go to either branch.

    Notes
    -----
    Numbered branches (integer keys 1..255) keep their numbers as label values; named
    ones are labelled 1, 2, ... in the order given.
    """
    if not isinstance(liver_label, sitk.Image) or liver_label.GetDimension() != 3:
        raise InputError("liver_label: expected a 3D SimpleITK label image")
    names, values, points, owner = _branch_table(branches)
    liver = sitk.GetArrayViewFromImage(liver_label)
    zyx = np.argwhere(liver >= LIVER_VALUE)
    if len(zyx) == 0:
        raise InputError("the liver label image has no parenchyma voxel (value >= 1)")
    centres = index_to_physical(liver_label, zyx[:, ::-1].astype(np.float64))
    _, nearest = cKDTree(points).query(centres, k=1, workers=workers)
    territory = np.asarray(values, dtype=np.uint8)[owner[nearest]]
    array = np.zeros(liver.shape, dtype=np.uint8)
    array[tuple(zyx.T)] = territory
    labelmap = sitk.GetImageFromArray(array)
    labelmap.CopyInformation(liver_label)
    counts = np.bincount(territory, minlength=256)
    voxel_ml = _voxel_ml(liver_label)
    volumes = {name: float(counts[value]) * voxel_ml for name, value in zip(names, values, strict=True)}
    return Territories(labelmap, names, values, volumes, liver_label)


def _tumour_masks(territories: Territories, tumours) -> list[np.ndarray]:
    """Boolean (z, y, x) masks of each tumour on the territories' grid."""
    from .geometry import label_from_surface

    reference = territories.labelmap
    if tumours is None:
        tumours = territories.liver_label
    if isinstance(tumours, sitk.Image):
        if tumours.GetSize() != reference.GetSize():
            raise InputError("the tumour label image is not on the liver label's grid: resample it")
        array = sitk.GetArrayViewFromImage(tumours)
        present = [v for v in np.unique(array) if v >= FIRST_TUMOUR_VALUE]
        return [array == v for v in present]
    masks = []
    for index, tumour in enumerate(tumours):
        mask = sitk.GetArrayViewFromImage(label_from_surface(tumour, reference, value=1)) > 0
        if not mask.any():
            raise InputError(f"tumour {index + 1} covers no voxel of the liver label's grid")
        masks.append(mask)
    return masks
