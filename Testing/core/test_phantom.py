"""Phantoms: exact truth, and frames honoured by labelmaps and meshes."""

from __future__ import annotations

import numpy as np
import pytest
import SimpleITK as sitk

from liverplan import InputError, geometry, phantom
from liverplan.cases.case import FIRST_TUMOUR_VALUE, LIVER_VALUE


def rotation(ax: float, ay: float, az: float) -> np.ndarray:
    cx, sx, cy, sy, cz, sz = np.cos(ax), np.sin(ax), np.cos(ay), np.sin(ay), np.cos(az), np.sin(az)
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return rz @ ry @ rx


OBLIQUE = rotation(0.3, -0.5, 0.7)


def voxel_volume_ml(label: sitk.Image, values=(LIVER_VALUE,)) -> float:
    count = np.isin(sitk.GetArrayViewFromImage(label), values).sum()
    return float(count * np.prod(label.GetSpacing()) / 1000.0)


def all_liver_values(case):
    return [LIVER_VALUE] + [FIRST_TUMOUR_VALUE + i for i in range(len(case.tumours))]


@pytest.mark.parametrize(
    "spacing, direction",
    [((1.0, 1.0, 1.0), None), ((0.7, 0.9, 1.6), OBLIQUE.ravel()), ((0.8, 0.8, 2.5), None)],
)
def test_ellipsoid_volumes_match_analytic_truth(spacing, direction):
    case = phantom.ellipsoid_case(spacing_mm=spacing, direction=direction, center_mm=(12.0, -7.0, 30.0))
    truth = case.truth["liver_ml"]
    assert truth == pytest.approx(4 / 3 * np.pi * 90 * 70 * 60 / 1000)
    assert voxel_volume_ml(case.liver_label, all_liver_values(case)) == pytest.approx(truth, rel=0.01)
    assert geometry.enclosed_volume_mm3(case.liver) / 1000 == pytest.approx(truth, rel=0.005)
    assert geometry.is_closed(case.liver)
    tumour_voxels = voxel_volume_ml(case.liver_label, (FIRST_TUMOUR_VALUE,))
    assert tumour_voxels == pytest.approx(case.truth["tumour_ml"][0], rel=0.03)
    assert np.allclose(case.liver_label.GetDirection(), np.eye(3).ravel() if direction is None else direction)


def test_labelmap_points_map_to_the_mesh_frame():
    """An asymmetric phantom: the tumour's voxel centroid (physical space) is where the mesh is."""
    case = phantom.ellipsoid_case(
        tumours=(((40.0, -25.0, 18.0), 12.0), ((-30.0, 20.0, -10.0), 8.0)),
        spacing_mm=(0.9, 1.1, 1.3),
        direction=OBLIQUE.ravel(),
        center_mm=(5.0, 3.0, -2.0),
    )
    array = sitk.GetArrayViewFromImage(case.liver_label)
    for index, tumour in enumerate(case.tumours):
        kji = np.argwhere(array == FIRST_TUMOUR_VALUE + index)
        centroid = geometry.index_to_physical(case.liver_label, kji[:, ::-1].mean(axis=0))
        assert np.allclose(centroid, geometry.centre_of_mass(tumour), atol=0.15)
        assert np.allclose(centroid, case.truth["tumour_centres_mm"][index], atol=0.15)
    # SimpleITK's own index -> physical mapping agrees with ours.
    probe = (3.5, 7.25, 11.0)
    assert np.allclose(
        geometry.index_to_physical(case.liver_label, probe),
        case.liver_label.TransformContinuousIndexToPhysicalPoint(probe),
    )


def test_liver_like_case_is_not_convex_and_has_exact_volume():
    case = phantom.liver_like_case()
    truth = case.truth["liver_ml"]
    assert geometry.enclosed_volume_mm3(case.liver) / 1000 == pytest.approx(truth, rel=0.005)
    assert voxel_volume_ml(case.liver_label, all_liver_values(case)) == pytest.approx(truth, rel=0.01)
    # The groove at x = 0 on top: the surface there is far below the ellipsoid's top.
    points = geometry.points_of(case.liver)
    top_at_groove = points[np.abs(points[:, 0]) < 2, 2].max()
    top_of_lobes = points[:, 2].max()
    assert top_at_groove < top_of_lobes - 15.0
    # Not convex: the segment between the two lobe tops leaves the solid.
    hull_volume = __import__("scipy.spatial", fromlist=["ConvexHull"]).ConvexHull(points).volume
    assert hull_volume > 1.02 * truth * 1000


def test_phantom_rejects_bad_parameters():
    with pytest.raises(InputError, match="semi_axes_mm"):
        phantom.ellipsoid_case(semi_axes_mm=(10, -1, 5))
    with pytest.raises(InputError, match="radius"):
        phantom.ellipsoid_case(tumours=(((0, 0, 0), -3),))
    with pytest.raises(InputError, match="orthonormal"):
        phantom.ellipsoid_case(direction=(1, 0, 0, 0, 2, 0, 0, 0, 1))
