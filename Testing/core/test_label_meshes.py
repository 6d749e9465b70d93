"""Surfaces of label-image cases: made on the label's box (the same surface as on the whole
image), on a coarser grid when the fine one would be very large (volume checked, else the
fine one), and the reading helpers that spare scans of a CT-sized grid."""

from __future__ import annotations

import numpy as np
import pytest
import SimpleITK as sitk
import vtk
from scipy import ndimage

from liverplan import casefiles, geometry, io, layouts, phantom
from liverplan.errors import InputError


def _ellipsoid_label(spacing=(1.0, 1.0, 1.0), semi_axes=(40.0, 30.0, 25.0), size=(120, 100, 80), centre=(5.0, -3.0, 2.0)):
    """A label image of an ellipsoid, off the grid's centre so the box is not the image."""
    image = sitk.Image(list(size), sitk.sitkUInt8)
    image.SetSpacing(spacing)
    image.SetOrigin([-0.5 * (n - 1) * s for n, s in zip(size, spacing)])
    zyx = np.indices(size[::-1]).reshape(3, -1).T[:, ::-1]
    points = geometry.index_to_physical(image, zyx.astype(np.float64))
    inside = np.sum(((points - centre) / np.asarray(semi_axes)) ** 2, axis=1) <= 1.0
    array = inside.reshape(size[::-1]).astype(np.uint8)
    result = sitk.GetImageFromArray(array)
    result.CopyInformation(image)
    return result, 4.0 / 3.0 * np.pi * np.prod(semi_axes)


def _boundary_edges(mesh) -> int:
    triangles = geometry.triangles_of(mesh)
    edges = np.sort(triangles[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    return int(np.sum(counts != 2))


def test_surface_on_the_box_is_the_surface_on_the_image():
    image, _ = _ellipsoid_label(spacing=(0.8, 0.9, 1.2))
    whole = geometry.surface_from_label(image, 1)
    boxed = casefiles._label_mesh(image, 1, "ellipsoid")
    assert boxed.GetNumberOfPolys() == whole.GetNumberOfPolys()
    np.testing.assert_allclose(geometry.points_of(boxed), geometry.points_of(whole), atol=1e-5)  # float32 points of the filters
    np.testing.assert_array_equal(geometry.triangles_of(boxed), geometry.triangles_of(whole))
    # A given box (as the tumours' from their connected parts) gives the same.
    box = casefiles._bounding_box(sitk.GetArrayViewFromImage(image) > 0)
    given = casefiles._label_mesh(image, 1, "ellipsoid", box=box)
    np.testing.assert_allclose(geometry.points_of(given), geometry.points_of(whole), atol=1e-5)  # float32 points of the filters


def test_empty_label_is_refused_with_the_file_name():
    image = sitk.Image([20, 20, 20], sitk.sitkUInt8)
    with pytest.raises(InputError, match="masks.nrrd: .*no voxel"):
        casefiles._label_mesh(image, 1, "masks.nrrd")


def test_large_surface_is_made_coarser_with_its_volume(monkeypatch):
    image, exact_mm3 = _ellipsoid_label(spacing=(0.7, 0.7, 1.0), size=(150, 120, 80))
    fine = geometry.surface_from_label(image, 1)
    monkeypatch.setattr(casefiles, "MAX_LABEL_TRIANGLES", fine.GetNumberOfPolys() // 2)
    coarse = casefiles._label_mesh(image, 1, "ellipsoid")
    assert coarse.GetNumberOfPolys() < fine.GetNumberOfPolys() / 3
    assert _boundary_edges(coarse) == 0
    voxels_mm3 = np.count_nonzero(sitk.GetArrayViewFromImage(image)) * 0.7 * 0.7 * 1.0
    assert geometry.enclosed_volume_mm3(coarse) == pytest.approx(voxels_mm3, rel=casefiles.COARSE_VOLUME_TOLERANCE)
    assert geometry.enclosed_volume_mm3(coarse) == pytest.approx(exact_mm3, rel=0.02)
    # Within about a coarse voxel of the fine surface everywhere.
    distance = vtk.vtkImplicitPolyDataDistance()
    distance.SetInput(fine)
    gaps = [abs(distance.EvaluateFunction(p)) for p in geometry.points_of(coarse)[::10]]
    assert max(gaps) < casefiles.COARSE_VOXEL_MM


def test_thin_structure_keeps_its_fine_surface(monkeypatch):
    # A plate 2 voxels thick: on 3-voxel blocks it would lose most of its volume.
    array = np.zeros((40, 60, 60), np.uint8)
    array[20:22, 10:50, 10:50] = 1
    image = sitk.GetImageFromArray(array)
    image.SetSpacing((0.7, 0.7, 0.7))
    fine = geometry.surface_from_label(image, 1)
    monkeypatch.setattr(casefiles, "MAX_LABEL_TRIANGLES", 10)
    kept = casefiles._label_mesh(image, 1, "plate")
    assert kept.GetNumberOfPolys() == fine.GetNumberOfPolys()


def test_coarse_blocks_do_not_depend_on_the_box(monkeypatch):
    image, _ = _ellipsoid_label(spacing=(0.7, 0.7, 1.0), size=(150, 120, 80))
    monkeypatch.setattr(casefiles, "MAX_LABEL_TRIANGLES", 100)
    array = sitk.GetArrayViewFromImage(image) > 0
    box = casefiles._bounding_box(array)
    wider = tuple(slice(max(b.start - 3, 0), b.stop + 2) for b in box)
    a = casefiles._label_mesh(image, 1, "e", box=box)
    b = casefiles._label_mesh(image, 1, "e", box=wider)
    np.testing.assert_allclose(geometry.points_of(a), geometry.points_of(b), atol=1e-5)  # float32 points of the filters


@pytest.mark.parametrize(
    "array",
    [
        np.array([[[0, 3, 3], [7, 0, 255]]], np.uint8),
        np.array([[[0, 255], [255, 0]]], np.uint8),
        np.array([[[1, 1], [1, 1]]], np.uint8),
        np.array([[[0, 1000, 65000], [2, 2, 2]]], np.uint16),
        np.array([[[-5, 0, 3], [3, 9, -5]]], np.int16),
        np.array([[[0, 10**9], [5, 0]]], np.int64),
        np.array([[[True, False], [True, True]]]),
        np.zeros((0, 2, 2), np.uint8),
    ],
)
def test_values_present_match_unique(array):
    found = casefiles._values_present(array)
    np.testing.assert_array_equal(found, np.unique(array))
    assert found.dtype == np.unique(array).dtype


def test_values_present_over_many_slabs():
    rng = np.random.default_rng(3)
    array = np.zeros((300, 128, 128), np.uint8)
    array[rng.integers(0, 300, 50), rng.integers(0, 128, 50), rng.integers(0, 128, 50)] = rng.integers(1, 40, 50)
    np.testing.assert_array_equal(casefiles._values_present(array), np.unique(array))


def test_components_in_the_box_are_the_whole_image_components():
    image, _ = _ellipsoid_label()
    mask = np.zeros(sitk.GetArrayViewFromImage(image).shape, bool)
    mask[10:14, 20:30, 40:44] = True
    mask[50:60, 70:75, 5:9] = True
    mask[14, 30, 44] = True  # touches the first corner to corner: 26-connected to it
    found = casefiles._components(mask, image, 0.0)
    labels, count = ndimage.label(mask, structure=np.ones((3, 3, 3), bool))
    assert len(found) == count == 2
    for (volume, centroid, (box, inside)), label in zip(found, range(1, count + 1)):
        expected = labels == label
        assert volume == pytest.approx(np.count_nonzero(expected))
        whole = np.zeros_like(mask)
        whole[box] = inside
        np.testing.assert_array_equal(whole, expected)
        zyx = np.argwhere(expected).mean(axis=0)
        np.testing.assert_allclose(centroid, geometry.index_to_physical(image, zyx[None, ::-1])[0])


def test_label_case_folder_reads_to_a_coarse_liver(tmp_path, monkeypatch):
    """A 3D-IRCADb folder: the liver coarse, the tumour and vessels as before, the volumes kept."""
    case = phantom.ellipsoid_case((45.0, 35.0, 30.0), tumours=(((10.0, 0.0, 0.0), 8.0),), spacing_mm=(0.7, 0.7, 1.0))
    array = sitk.GetArrayFromImage(case.liver_label)

    def write(name, mask):
        image = sitk.GetImageFromArray((255 * mask).astype(np.uint8))
        image.CopyInformation(case.liver_label)
        io.write_image(image, tmp_path / name)

    write("liver.nrrd", array > 0)
    write("livertumor01.nrrd", array >= 2)
    fine = layouts.read_case(tmp_path)
    monkeypatch.setattr(casefiles, "MAX_LABEL_TRIANGLES", fine.liver.GetNumberOfPolys() // 2)
    coarse = layouts.read_case(tmp_path)
    assert coarse.liver.GetNumberOfPolys() < fine.liver.GetNumberOfPolys() / 3
    assert coarse.tumours[0].GetNumberOfPolys() == fine.tumours[0].GetNumberOfPolys()
    liver_mm3 = 4.0 / 3.0 * np.pi * 45.0 * 35.0 * 30.0
    assert geometry.enclosed_volume_mm3(coarse.liver) == pytest.approx(liver_mm3, rel=0.02)
    assert geometry.enclosed_volume_mm3(coarse.liver) == pytest.approx(geometry.enclosed_volume_mm3(fine.liver), rel=0.01)
    np.testing.assert_array_equal(sitk.GetArrayViewFromImage(coarse.liver_label), sitk.GetArrayViewFromImage(fine.liver_label))


@pytest.mark.parametrize("spacing", [1.0, (0.7, 0.9, 1.3)])
def test_labelmap_tumours_on_their_box_match_the_whole_grid(spacing):
    """case.labelmap voxelises each tumour on the grid's part around it: the same voxels as
    on the whole grid (an independent voxelisation), a tumour reaching past the liver too."""
    from liverplan.cases.case import FIRST_TUMOUR_VALUE, Case

    source = phantom.ellipsoid_case(
        (40.0, 30.0, 25.0), tumours=(((10.0, 0.0, 0.0), 8.0), ((-33.0, 5.0, 0.0), 9.0)), vessels=False
    )
    case = Case(source.name, source.liver, source.tumours, {})  # meshes only: voxelised here
    label = case.labelmap(spacing)
    expected = sitk.GetArrayFromImage(geometry.label_from_surface(case.liver, label, value=1))
    for index, tumour in enumerate(case.tumours):
        inside = sitk.GetArrayFromImage(geometry.label_from_surface(tumour, label, value=1)) > 0
        expected[inside] = FIRST_TUMOUR_VALUE + index
    np.testing.assert_array_equal(sitk.GetArrayViewFromImage(label), expected)
    assert set(np.unique(expected)) == {0, 1, 2, 3}


@pytest.mark.parametrize("values", [[1], [1, 2, 3], [2, 1], [0, 5, 9], list(range(3, 40, 3)), [7, 7]])
def test_is_in_matches_isin(values):
    array = np.random.default_rng(1).integers(0, 12, (6, 7, 8)).astype(np.uint8)
    np.testing.assert_array_equal(casefiles._is_in(array, np.asarray(values)), np.isin(array, values))
