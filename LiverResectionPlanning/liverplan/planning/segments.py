"""Vascular territories and anatomical (segment-based) resection plans (METHOD.md section 7).

A vascular territory is the parenchyma fed by one vessel branch: every parenchyma voxel
takes the label of the nearest labelled vessel point (nearest-branch classification of
the portal tree, e.g. one branch per Couinaud segment). When the case has Couinaud
segments (TotalSegmentator's ``liver_segment_N``, a label image with values 1-8), the
segments are the territories (:func:`couinaud_territories`). An anatomical plan (AR) removes
every territory holding tumour (or within a margin of it), and reports the same
:class:`~liverplan.stages.volumetry.Volumetry` and :class:`~liverplan.stages.margins.Margin` results as
a parenchyma-sparing plan (PSR), so both compare field by field (:mod:`liverplan.cohort.study`).

Frames: every point is in millimetres in the images' physical space (LPS).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
import SimpleITK as sitk
from scipy import ndimage
from scipy.spatial import cKDTree
from vtkmodules.vtkCommonDataModel import vtkPolyData

from ..cases.case import FIRST_TUMOUR_VALUE, LIVER_VALUE
from ..errors import InputError, InvalidPlanError
from ..kernels.geometry import (
    as_points,
    index_to_physical,
    index_to_physical_matrix,
    label_from_surface,
    polydata_from_arrays,
    surface_from_label,
)

__all__ = [
    "Territories",
    "AnatomicalPlan",
    "vascular_territories",
    "couinaud_territories",
    "branches_from_label",
    "anatomical_plan",
    "resection_boundary",
]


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
    # Sliding-midpoint splits suit points clustered along vessels: half the query time of
    # the median-split tree on a real portal tree (benchmarks/bench_segments.py).
    tree = cKDTree(points, balanced_tree=False, compact_nodes=False)
    _, nearest = tree.query(centres, k=1, workers=workers)
    territory = np.asarray(values, dtype=np.uint8)[owner[nearest]]
    array = np.zeros(liver.shape, dtype=np.uint8)
    array[tuple(zyx.T)] = territory
    labelmap = sitk.GetImageFromArray(array)
    labelmap.CopyInformation(liver_label)
    counts = np.bincount(territory, minlength=256)
    voxel_ml = _voxel_ml(liver_label)
    volumes = {name: float(counts[value]) * voxel_ml for name, value in zip(names, values, strict=True)}
    return Territories(labelmap, names, values, volumes, liver_label)


def couinaud_territories(liver_label: sitk.Image, segments: sitk.Image) -> Territories:
    """Territories that are the Couinaud segments of a segment label image.

    Parameters
    ----------
    liver_label : SimpleITK.Image
        Label image; every voxel of value >= 1 is parenchyma (tumours included).
    segments : SimpleITK.Image
        Couinaud segments: 0 outside, n in segment S<n> (1..8), e.g. ``Case.segments``.
        Another grid than ``liver_label``'s is resampled onto it (nearest neighbour, in
        physical space).

    Returns
    -------
    Territories
        Named ``S1`` .. ``S8`` (those present), label value n for S<n>. A parenchyma voxel
        outside every segment (segmentations rarely tile the liver mask exactly) takes the
        segment of the nearest segment voxel (Euclidean, physical spacing).
    """
    if not isinstance(segments, sitk.Image) or segments.GetDimension() != 3:
        raise InputError("segments: expected a 3D SimpleITK label image of Couinaud segments (values 1..8)")
    same = segments.GetSize() == liver_label.GetSize() and np.allclose(
        segments.GetOrigin() + segments.GetSpacing() + segments.GetDirection(),
        liver_label.GetOrigin() + liver_label.GetSpacing() + liver_label.GetDirection(), atol=1e-5,
    )
    if not same:
        segments = sitk.Resample(segments, liver_label, sitk.Transform(), sitk.sitkNearestNeighbor, 0)
    array = sitk.GetArrayFromImage(segments).astype(np.int64)
    if array.min() < 0 or array.max() > 8:
        raise InputError(f"segments: Couinaud values are 1..8, found {array.min()}..{array.max()}")
    parenchyma = sitk.GetArrayViewFromImage(liver_label) >= LIVER_VALUE
    covered = array > 0
    if not (covered & parenchyma).any():
        raise InputError("the Couinaud segments do not overlap the liver: are they on the liver's image?")
    missing = parenchyma & ~covered
    if missing.any():
        spacing_zyx = np.array(liver_label.GetSpacing()[::-1], dtype=np.float64)
        nearest = ndimage.distance_transform_edt(~covered, sampling=spacing_zyx, return_distances=False,
                                                 return_indices=True)
        array[missing] = array[tuple(index[missing] for index in nearest)]
    territory = np.where(parenchyma, array, 0).astype(np.uint8)
    values = tuple(int(v) for v in np.unique(territory) if v > 0)
    labelmap = sitk.GetImageFromArray(territory)
    labelmap.CopyInformation(liver_label)
    counts = np.bincount(territory.ravel(), minlength=9)
    names = tuple(f"S{v}" for v in values)
    volumes = {f"S{v}": float(counts[v]) * _voxel_ml(liver_label) for v in values}
    return Territories(labelmap, names, values, volumes, liver_label)


def _tumour_masks(territories: Territories, tumours, parenchyma: np.ndarray) -> list[np.ndarray]:
    """Boolean (z, y, x) mask of each tumour, restricted to the parenchyma.

    With meshes, tumour i is the voxel centres inside ``tumours[i]`` and the voxels of label
    ``FIRST_TUMOUR_VALUE + i`` (as the PSR volumetry counts them); without, one tumour per
    tumour label present, in increasing label order.
    """
    label = sitk.GetArrayViewFromImage(territories.liver_label)
    if tumours is None:
        values = np.unique(label)
        masks = [label == value for value in values[values >= FIRST_TUMOUR_VALUE]]
    else:
        tumours = [tumours] if isinstance(tumours, vtkPolyData) else list(tumours)
        masks = []
        for index, mesh in enumerate(tumours):
            if not isinstance(mesh, vtkPolyData):
                raise InputError(
                    f"tumours[{index}] must be a closed vtkPolyData surface, got {type(mesh).__name__}"
                )
            inside = sitk.GetArrayFromImage(label_from_surface(mesh, territories.labelmap)) > 0
            masks.append(inside | (label == FIRST_TUMOUR_VALUE + index))
    masks = [mask & parenchyma for mask in masks]
    if not masks:
        raise InputError("no tumour: give tumour meshes or a label image with tumour labels (2, 3, ...)")
    for index, mask in enumerate(masks):
        if not mask.any():
            raise InputError(
                f"tumour {index + 1} covers no parenchyma voxel: is it in the liver's frame (LPS, mm)?"
            )
    return masks


def _near(mask: np.ndarray, spacing_zyx: np.ndarray, margin_mm: float) -> np.ndarray:
    """Voxels whose centre is within margin_mm of a voxel centre of ``mask`` (mask included)."""
    if margin_mm <= 0:
        return mask
    # The distance transform is computed in the tumour's box grown by the margin only.
    reach = np.ceil(margin_mm / spacing_zyx).astype(int) + 1
    where = np.argwhere(mask)
    low = np.maximum(where.min(axis=0) - reach, 0)
    high = np.minimum(where.max(axis=0) + reach + 1, mask.shape)
    box = tuple(slice(a, b) for a, b in zip(low, high, strict=True))
    near = np.zeros_like(mask)
    near[box] = ndimage.distance_transform_edt(~mask[box], sampling=spacing_zyx) <= margin_mm
    return near


def resection_boundary(resected: np.ndarray, remnant: np.ndarray, image: sitk.Image) -> vtkPolyData:
    """The voxel faces between resected and remnant parenchyma, as a triangle mesh.

    Parameters
    ----------
    resected, remnant : (z, y, x) bool ndarray
        Disjoint masks on the grid of ``image``.
    image : SimpleITK.Image
        The grid (origin, spacing, direction honoured).

    Returns
    -------
    vtkPolyData of triangles (two per face) in physical space (LPS, mm), normals pointing
    from the resected side to the remnant; empty when the masks do not touch. Faces on the
    liver's outer surface (resected next to background) are not part of it: this is the
    cut surface inside the liver.
    """
    corners_all, normals = [], []
    for axis in range(3):  # numpy axis: 0 = k, 1 = j, 2 = i
        lower = [slice(None)] * 3
        upper = [slice(None)] * 3
        lower[axis], upper[axis] = slice(None, -1), slice(1, None)
        for first, second, sign in ((resected, remnant, 1.0), (remnant, resected, -1.0)):
            zyx = np.argwhere(first[tuple(lower)] & second[tuple(upper)])
            if len(zyx) == 0:
                continue
            centre = zyx[:, ::-1].astype(np.float64)
            index_axis = 2 - axis  # the (i, j, k) axis of the numpy axis
            centre[:, index_axis] += 0.5
            b, c = (index_axis + 1) % 3, (index_axis + 2) % 3
            offsets = np.zeros((4, 3))
            offsets[:, b] = (-0.5, 0.5, 0.5, -0.5)
            offsets[:, c] = (-0.5, -0.5, 0.5, 0.5)
            corners_all.append(centre[:, None, :] + offsets[None, :, :])
            normal = np.zeros(3)
            normal[index_axis] = sign
            normals.append(np.repeat(normal[None, :], len(zyx), axis=0))
    if not corners_all:
        return polydata_from_arrays(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64))
    corners = np.concatenate(corners_all)  # (f, 4, 3) continuous indices
    normal_index = np.concatenate(normals)
    # Corners are on the half-integer lattice: merge them exactly through doubled indices.
    keys = np.round(2.0 * corners.reshape(-1, 3)).astype(np.int64)
    unique, inverse = np.unique(keys, axis=0, return_inverse=True)
    quads = inverse.reshape(-1, 4)
    triangles = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    points = index_to_physical(image, unique / 2.0)
    # Orient every triangle so that its normal points from resected to remnant (physical).
    a, b, c = (points[triangles[:, k]] for k in range(3))
    wanted = np.concatenate([normal_index, normal_index]) @ index_to_physical_matrix(image)[:3, :3].T
    flip = np.einsum("ij,ij->i", np.cross(b - a, c - a), wanted) < 0
    triangles[flip] = triangles[flip][:, ::-1]
    return polydata_from_arrays(points, triangles)


@dataclass(frozen=True)
class AnatomicalPlan:
    """An anatomical (segment-based) resection: the territories holding tumour removed.

    Attributes
    ----------
    volumetry : liverplan.stages.volumetry.Volumetry
        The same fields as a PSR plan's (no region growth: ``seeds_used`` is empty and
        ``barrier_voxels`` 0).
    margins : tuple of liverplan.stages.margins.Margin
        Per tumour, the distances from the tumour to the resection boundary (``boundary``).
    resected_territories : tuple of str
        Names of the removed territories, in the territories' order.
    tumour_territories : tuple of tuple of str
        Per tumour, the territories holding at least one of its voxels.
    boundary : vtkPolyData
        The cut surface: voxel faces between resected and remnant parenchyma (LPS, mm).
    margin_mm : float
        The ``margin_mm`` the territories were chosen with.
    warnings : tuple of str
    """

    volumetry: object
    margins: tuple
    resected_territories: tuple[str, ...]
    tumour_territories: tuple[tuple[str, ...], ...]
    boundary: vtkPolyData = field(repr=False)
    margin_mm: float = 0.0
    warnings: tuple[str, ...] = ()


def anatomical_plan(
    territories: Territories,
    tumours=None,
    *,
    margin_mm: float = 0.0,
    liver=None,
    threshold_mm: float = 10.0,
) -> AnatomicalPlan:
    """Plan an anatomical resection: remove every territory holding tumour or near it.

    Parameters
    ----------
    territories : Territories
        From :func:`vascular_territories`.
    tumours : sequence of vtkPolyData, optional
        Closed tumour surfaces (LPS, mm). Tumour i is the voxels whose centre is inside
        ``tumours[i]``, plus the voxels of label ``2 + i`` of the liver label. Default: the
        tumour labels of the liver label image only (their surfaces are extracted for the
        margins).
    margin_mm : float >= 0
        Also remove every territory with a voxel centre within this distance of a tumour
        voxel centre (Euclidean distance transform in physical units). 0: only the
        territories holding tumour voxels.
    liver : vtkPolyData, optional
        Liver surface, passed to :func:`liverplan.stages.margins.safety_margins`.
    threshold_mm : float
        Margin threshold of ``Margin.fraction_below_threshold``.

    Returns
    -------
    AnatomicalPlan
        Its ``volumetry`` and ``margins`` are the types a PSR plan reports, so the two
        plans compare field by field (:func:`liverplan.cohort.study.plan_rows`).

    Notes
    -----
    The resection boundary is the set of voxel faces between a resected and a remnant
    parenchyma voxel (:func:`resection_boundary`): the cut inside the liver, without the
    liver's own surface. The margin of tumour i is the distance from its surface to that
    boundary (:func:`liverplan.stages.margins.safety_margins` on the boundary mesh), exact for
    the voxelised cut: face centres and corners lie halfway between voxel centres, so the
    boundary is within half a voxel of the territories' true interface.

    Raises
    ------
    InputError
        No tumour in the liver, a tumour outside it, a negative margin.
    InvalidPlanError
        The tumours reach every territory: no remnant would be left.
    """
    from ..stages.volumetry import Volumetry

    if not isinstance(territories, Territories):
        raise InputError("territories: expected the result of vascular_territories()")
    margin_mm = float(margin_mm)
    if not np.isfinite(margin_mm) or margin_mm < 0:
        raise InputError(f"margin_mm must be a finite distance >= 0, got {margin_mm}")
    labelmap = territories.labelmap
    array = sitk.GetArrayViewFromImage(labelmap)
    parenchyma = array > 0
    masks = _tumour_masks(territories, tumours, parenchyma)
    spacing_zyx = np.array(labelmap.GetSpacing()[::-1], dtype=np.float64)
    name_of = dict(zip(territories.values, territories.names, strict=True))
    holding = tuple(tuple(name_of[v] for v in np.unique(array[mask])) for mask in masks)
    chosen = set()
    for mask in masks:
        chosen.update(int(v) for v in np.unique(array[_near(mask, spacing_zyx, margin_mm) & parenchyma]))
    resected_names = tuple(
        n for n, v in zip(territories.names, territories.values, strict=True) if v in chosen
    )
    resected = np.isin(array, sorted(chosen)) & parenchyma
    remnant = parenchyma & ~resected
    if not remnant.any():
        raise InvalidPlanError(
            "the tumours reach every territory: an anatomical resection would remove the whole liver "
            + ("(lower margin_mm)" if margin_mm > 0 else "(no remnant)")
        )
    voxel_ml = _voxel_ml(labelmap)
    total, removed = int(parenchyma.sum()), int(resected.sum())
    remnant_percent = 100.0 * (total - removed) / total
    warnings = []
    if remnant_percent < 30.0:
        warnings.append(
            f"the remnant is {remnant_percent:.1f} % of the liver: below 30 % (the usual minimum after "
            "chemotherapy, steatosis or cirrhosis; 20-30 % for a healthy liver)"
        )
    volumetry = Volumetry(
        resected_ml=removed * voxel_ml,
        remnant_ml=(total - removed) * voxel_ml,
        total_ml=total * voxel_ml,
        tumour_ml=int(np.logical_or.reduce(masks).sum()) * voxel_ml,
        remnant_percent=remnant_percent,
        resected_voxels=removed,
        remnant_voxels=total - removed,
        total_voxels=total,
        resected_mask=_mask_image(resected, labelmap),
        remnant_mask=_mask_image(remnant, labelmap),
        seeds_used=np.zeros((0, 3)),
        barrier_voxels=0,
        warnings=tuple(warnings),
    )
    boundary = resection_boundary(resected, remnant, labelmap)
    margins = _margins(boundary, tumours, masks, labelmap, liver, threshold_mm)
    return AnatomicalPlan(
        volumetry, tuple(margins), resected_names, holding, boundary, margin_mm, tuple(warnings)
    )


def _mask_image(mask: np.ndarray, reference: sitk.Image) -> sitk.Image:
    image = sitk.GetImageFromArray(mask.astype(np.uint8))
    image.CopyInformation(reference)
    return image


def _margins(boundary, tumours, masks, labelmap, liver, threshold_mm):
    from ..stages.margins import safety_margins

    if tumours is None:
        # Tumours given by label only: their surfaces as the model generation makes them.
        tumours = [surface_from_label(_mask_image(mask, labelmap), 1) for mask in masks]
    elif isinstance(tumours, vtkPolyData):
        tumours = [tumours]
    return safety_margins(boundary, list(tumours), liver=liver, threshold_mm=threshold_mm)
