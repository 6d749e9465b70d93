"""A re-evaluation's volumetry reuses the last growth's box and gives a fresh growth's voxels.

On a label image ``labelmaps.case_labelmap`` shares, the growth first labels the box of
the last growth (grown by a margin) and keeps that labelling only when the grown part has
no free neighbour outside the box. Oracle: the same call on an unshared copy of the image,
which always runs the SimpleITK flood fill of the whole liver box; voxel for voxel, for a
sequence of edits as a drag makes them (small moves, a local bump of the surface, a move
that enlarges the resected part beyond the box, a surface that leaks).
"""

from __future__ import annotations

import numpy as np
import pytest
import SimpleITK as sitk

from liverplan import labelmaps, phantom
from liverplan.errors import ResectionLeakError
from liverplan.kernels.geometry import polydata_from_arrays
from liverplan.stages.volumetry import resection_volumes

SEMI_AXES = np.array([60.0, 45.0, 40.0])
TUMOURS = (((42.0, -5.0, 3.0), 6.0), ((38.0, 16.0, 0.0), 5.0))


def bumped_plane(x: float, *, bump_mm: float = 0.0, centre=(0.0, 0.0), half_mm: float = 90.0, resolution: int = 61):
    """The plane x = ``x`` (normal -x, towards the remnant), moved along +x by a Gaussian
    bump of height ``bump_mm`` around ``centre`` (y, z): a control point dragged."""
    s = np.linspace(-half_mm, half_mm, resolution)
    y, z = np.meshgrid(s, s, indexing="ij")
    height = bump_mm * np.exp(-((y - centre[0]) ** 2 + (z - centre[1]) ** 2) / (2 * 12.0**2))
    points = np.stack([x + height, y, z], axis=-1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(resolution - 1), np.arange(resolution - 1), indexing="ij")
    a = (i * resolution + j).ravel()
    r = resolution
    triangles = np.concatenate([np.stack([a, a + r, a + r + 1], 1), np.stack([a, a + r + 1, a + 1], 1)])
    return polydata_from_arrays(points, triangles)


def same_result(result, oracle) -> None:
    assert (result.resected_voxels, result.remnant_voxels, result.total_voxels, result.barrier_voxels) == (
        oracle.resected_voxels, oracle.remnant_voxels, oracle.total_voxels, oracle.barrier_voxels
    )
    assert result.warnings == oracle.warnings
    resected = sitk.GetArrayViewFromImage(result.resected_mask)
    assert np.array_equal(resected, sitk.GetArrayViewFromImage(oracle.resected_mask))
    assert np.array_equal(sitk.GetArrayViewFromImage(result.remnant_mask), sitk.GetArrayViewFromImage(oracle.remnant_mask))


@pytest.fixture(scope="module")
def shared_and_copy():
    case = phantom.ellipsoid_case(SEMI_AXES, tumours=TUMOURS[:1], vessels=False)
    label = labelmaps.case_labelmap(case)
    return label, sitk.Image(label)


def test_drag_edits_reuse_the_last_box_and_match_a_fresh_growth(shared_and_copy):
    label, copy = shared_and_copy
    counts = labelmaps.growths
    edits = [
        (bumped_plane(30.3), None),  # the first growth: a flood fill
        (bumped_plane(30.3, bump_mm=3.0), "within"),  # a control point dragged by 3 mm
        (bumped_plane(30.3, bump_mm=3.0, centre=(8.0, -6.0)), "within"),
        (bumped_plane(32.8, bump_mm=-2.0), "within"),  # the whole surface 2.5 mm on
        (bumped_plane(20.3), "flood"),  # the resected part beyond the last box
        (bumped_plane(20.3, bump_mm=4.0), "within"),
        (bumped_plane(-10.0), "flood"),  # most of the liver: the box is too large to label
    ]
    for surface, expected in edits:
        before = dict(counts)
        result = resection_volumes(label, surface)
        oracle = resection_volumes(copy, surface)  # unshared: never a hint
        same_result(result, oracle)
        hinted = counts["within the hint box"] - before["within the hint box"]
        flooded = counts["flood fill"] - before["flood fill"] - 1  # the oracle's own flood fill
        if expected == "within":
            assert (hinted, flooded) == (1, 0)
        elif expected == "flood":
            # The labelling of the old box is refused (the grown part reaches its faces, or
            # the box is more than half the liver's).
            assert (hinted, flooded) == (0, 1)
        # The analytic check: the liver voxels with centres beyond the flat plane.
        if surface is edits[0][0]:
            array = sitk.GetArrayViewFromImage(label)
            x = label.GetOrigin()[0] + label.GetSpacing()[0] * np.arange(label.GetSize()[0])
            assert result.resected_voxels == int(((array >= 1) & (x[None, None, :] > 30.3)).sum())


def test_a_leak_is_found_with_the_reused_box_too(shared_and_copy):
    label, copy = shared_and_copy
    resection_volumes(label, bumped_plane(30.3))  # a box to reuse
    patch = bumped_plane(30.3, half_mm=15.0, resolution=21)  # its edge inside the liver
    messages = []
    for image in (label, copy):
        with pytest.raises(ResectionLeakError) as error:
            resection_volumes(image, patch)
        messages.append(str(error.value))
    assert messages[0] == messages[1]


def test_two_tumours_on_one_side_grow_within_the_reused_box():
    case = phantom.ellipsoid_case(SEMI_AXES, tumours=TUMOURS, vessels=False)
    label = labelmaps.case_labelmap(case)
    copy = sitk.Image(label)
    # A plane that keeps both tumours on its resected side, then drags of it (each
    # orientation of the mesh): every growth after the first labels the reused box.
    before = dict(labelmaps.growths)
    surfaces = (bumped_plane(28.3), bumped_plane(28.3, bump_mm=-3.0), bumped_plane(29.0, bump_mm=2.0, centre=(10.0, 0.0)))
    for surface in surfaces:
        flipped = polydata_from_arrays(*_reversed(surface))
        for mesh in (surface, flipped):
            result = resection_volumes(label, mesh)
            same_result(result, resection_volumes(copy, mesh))
            assert len(result.seeds_used) == 2
    assert labelmaps.growths["within the hint box"] - before["within the hint box"] == 2 * len(surfaces) - 1


def _reversed(surface):
    from vtk.util import numpy_support

    from liverplan.kernels.geometry import points_of

    cells = numpy_support.vtk_to_numpy(surface.GetPolys().GetConnectivityArray()).reshape(-1, 3)
    return points_of(surface), cells[:, ::-1].copy()
