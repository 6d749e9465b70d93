"""geometry: conversions, mesh checks, volumes, frames, label <-> surface."""

from __future__ import annotations

import numpy as np
import pytest
import SimpleITK as sitk

from liverplan import InputError, geometry, phantom
from liverplan.cases.case import Case

from .test_phantom import OBLIQUE


def cube_mesh(size=2.0):
    points = np.array([[x, y, z] for x in (0, size) for y in (0, size) for z in (0, size)], dtype=float)
    faces = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]]
    triangles = [[f[0], f[1], f[2]] for f in faces] + [[f[0], f[2], f[3]] for f in faces]
    return geometry.polydata_from_arrays(points, triangles)


def test_round_trip_arrays_and_closedness():
    mesh = cube_mesh()
    assert geometry.points_of(mesh).shape == (8, 3)
    assert geometry.triangles_of(mesh).shape == (12, 3)
    assert geometry.is_closed(mesh)
    assert geometry.enclosed_volume_mm3(mesh) == pytest.approx(8.0)
    assert np.allclose(geometry.centre_of_mass(mesh), [1, 1, 1])
    open_mesh = geometry.polydata_from_arrays(geometry.points_of(mesh), geometry.triangles_of(mesh)[:-1])
    counts = geometry.edge_counts(open_mesh)
    assert counts["boundary"] == 3 and not geometry.is_closed(open_mesh)


def test_centre_of_mass_is_of_the_solid_not_of_the_vertices():
    # A cube whose top face is subdivided finely: the vertex mean moves up, the solid's does not.
    source = __import__("vtk").vtkCubeSource()
    source.SetBounds(0, 2, 0, 2, 0, 2)
    source.Update()
    cube = geometry.clean_triangulate(source.GetOutput())
    points, triangles = geometry.points_of(cube), geometry.triangles_of(cube)
    top = np.flatnonzero(np.all(np.isclose(points[triangles][:, :, 2], 2.0), axis=1))
    extra = []
    for t in top:  # split each top triangle at its centroid
        centroid = points[triangles[t]].mean(axis=0)
        extra.append(centroid)
    centroid_ids = len(points) + np.arange(len(top))
    new_triangles = [tri for i, tri in enumerate(triangles) if i not in set(top)]
    for t, c in zip(top, centroid_ids):
        a, b, d = triangles[t]
        new_triangles += [[a, b, c], [b, d, c], [d, a, c]]
    mesh = geometry.polydata_from_arrays(np.vstack([points, extra]), new_triangles)
    assert geometry.is_closed(mesh)
    assert geometry.points_of(mesh)[:, 2].mean() > 1.05
    assert np.allclose(geometry.centre_of_mass(mesh), [1, 1, 1], atol=1e-12)


def test_regions_split_and_small_ones_dropped():
    big = phantom.sphere_mesh((0, 0, 0), 10.0)
    small = phantom.sphere_mesh((40, 0, 0), 1.0)
    points = np.vstack([geometry.points_of(big), geometry.points_of(small)])
    triangles = np.vstack([geometry.triangles_of(big), geometry.triangles_of(small) + big.GetNumberOfPoints()])
    both = geometry.polydata_from_arrays(points, triangles)
    volumes = sorted(geometry.region_volumes_mm3(both))
    assert volumes[1] == pytest.approx(4 / 3 * np.pi * 1000, rel=0.01)
    assert geometry.enclosed_volume_mm3(geometry.largest_region(both)) == pytest.approx(volumes[1])
    kept = geometry.drop_small_regions(both, min_volume_mm3=10.0)
    assert geometry.enclosed_volume_mm3(kept) == pytest.approx(volumes[1])
    assert len(geometry.split_regions(both, min_volume_mm3=1.0)) == 2


def test_lps_ras_conversion_negates_x_and_y():
    points = np.array([[1.0, 2.0, 3.0], [-4.0, 5.0, -6.0]])
    assert np.allclose(geometry.lps_to_ras(points), [[-1, -2, 3], [4, -5, -6]])
    assert np.allclose(geometry.ras_to_lps(geometry.lps_to_ras(points)), points)


def test_as_points_rejects_bad_arrays():
    with pytest.raises(InputError, match="NaN"):
        geometry.as_points([[0, 0, np.nan]])
    with pytest.raises(InputError, match="shape"):
        geometry.as_points(np.zeros((4, 2)))
    with pytest.raises(InputError, match="at least 5"):
        geometry.as_points(np.zeros((4, 3)), min_count=5)


@pytest.mark.parametrize("spacing, direction", [((1, 1, 1), None), ((0.8, 1.1, 1.7), OBLIQUE.ravel())])
def test_surface_from_label_is_closed_and_overlays_the_labelmap(spacing, direction):
    """Labelmap-only case: meshes from the labels are closed, have the right volume and sit
    where the labelmap is (frame test with an asymmetric tumour)."""
    case = phantom.ellipsoid_case(spacing_mm=spacing, direction=direction, center_mm=(10, 20, -5))
    liver = geometry.surface_from_label(case.liver_label, (1, 2))
    tumour = geometry.surface_from_label(case.liver_label, 2)
    assert geometry.is_closed(liver) and geometry.is_closed(tumour)
    assert geometry.enclosed_volume_mm3(liver) / 1000 == pytest.approx(case.truth["liver_ml"], rel=0.01)
    assert np.allclose(geometry.centre_of_mass(liver), case.truth["center_mm"], atol=0.2)
    assert np.allclose(geometry.centre_of_mass(tumour), case.truth["tumour_centres_mm"][0], atol=0.2)
    # Mesh vertices lie on the analytic ellipsoid to within a voxel.
    points = geometry.points_of(liver) - case.truth["center_mm"]
    radius_ratio = np.sqrt(np.sum((points / case.truth["semi_axes_mm"]) ** 2, axis=1))
    assert np.abs(radius_ratio - 1).max() < max(spacing) / 55.0


def test_label_from_surface_on_an_oblique_grid():
    case = phantom.ellipsoid_case(spacing_mm=(0.9, 1.2, 1.4), direction=OBLIQUE.ravel())
    label = geometry.label_from_surface(case.liver, case.liver_label, value=1)
    assert label.GetSize() == case.liver_label.GetSize()
    volume = np.count_nonzero(sitk.GetArrayViewFromImage(label)) * np.prod(label.GetSpacing()) / 1000
    assert volume == pytest.approx(case.truth["liver_ml"], rel=0.01)
    # Voxel-by-voxel agreement with the analytic labelmap except on the boundary shell.
    analytic = sitk.GetArrayViewFromImage(case.liver_label) > 0
    ours = sitk.GetArrayViewFromImage(label) > 0
    assert np.count_nonzero(analytic != ours) < 0.01 * np.count_nonzero(analytic)


def test_case_labelmap_voxelises_meshes_when_no_labelmap_is_given():
    truth_case = phantom.ellipsoid_case()
    case = Case("mesh-only", truth_case.liver, truth_case.tumours)
    label = case.labelmap(1.0)
    array = sitk.GetArrayViewFromImage(label)
    assert np.count_nonzero(array) / 1000 == pytest.approx(truth_case.truth["liver_ml"], rel=0.01)
    assert np.count_nonzero(array == 2) / 1000 == pytest.approx(truth_case.truth["tumour_ml"][0], rel=0.03)
