"""MRML <-> liverplan adapters on real MRML nodes: frames (RAS/LPS), transforms, images,
segments, markups and tables.

Oracles: the RAS <-> LPS change written out by hand (negate x and y), SimpleITK's own
index-to-physical mapping, MRML's own IJK-to-RAS mapping, and analytic phantom volumes.
"""

from __future__ import annotations

import numpy as np
import pytest
import SimpleITK as sitk
import vtk
from vtk.util import numpy_support

from liverplan import InputError, phantom
from liverplan.kernels.geometry import enclosed_volume_mm3, points_of

from .conftest import slicer_or_skip

slicer = slicer_or_skip()
pytestmark = pytest.mark.slicer

from LiverResectionPlanningLib import adapters  # noqa: E402  (needs slicer)

FLIP = np.array([-1.0, -1.0, 1.0])


def _model(scene, polydata_lps, name="model"):
    node = scene.AddNewNodeByClass("vtkMRMLModelNode", name)
    adapters.set_model_polydata(node, polydata_lps)
    return node


def _linear_transform(scene, matrix):
    node = scene.AddNewNodeByClass("vtkMRMLLinearTransformNode")
    vtk_matrix = vtk.vtkMatrix4x4()
    for i in range(4):
        for j in range(4):
            vtk_matrix.SetElement(i, j, matrix[i][j])
    node.SetMatrixTransformToParent(vtk_matrix)
    return node


def test_model_node_holds_ras_and_gives_back_lps(scene):
    sphere = phantom.sphere_mesh((30.0, -15.0, 10.0), 12.0, resolution=24)
    node = _model(scene, sphere)
    ras = numpy_support.vtk_to_numpy(node.GetPolyData().GetPoints().GetData())
    np.testing.assert_allclose(ras, points_of(sphere) * FLIP, atol=1e-5)
    back = adapters.polydata_from_model_node(node)
    np.testing.assert_allclose(points_of(back), points_of(sphere), atol=1e-5)
    assert back.GetNumberOfCells() == sphere.GetNumberOfCells()


def test_normals_follow_the_change_of_frame(scene):
    normals = vtk.vtkPolyDataNormals()
    normals.SetInputData(phantom.sphere_mesh((5.0, 6.0, 7.0), 10.0, resolution=16))
    normals.Update()
    lps = normals.GetOutput()
    node = _model(scene, lps)
    ras_normals = numpy_support.vtk_to_numpy(node.GetPolyData().GetPointData().GetNormals())
    lps_normals = numpy_support.vtk_to_numpy(lps.GetPointData().GetNormals())
    np.testing.assert_allclose(ras_normals, lps_normals * FLIP, atol=1e-6)
    # Outward normals stay outward in RAS: they point away from the RAS centre.
    ras_points = numpy_support.vtk_to_numpy(node.GetPolyData().GetPoints().GetData())
    centre = np.array([5.0, 6.0, 7.0]) * FLIP
    assert np.all(np.einsum("ij,ij->i", ras_points - centre, ras_normals) > 0)


def test_model_under_a_transform_is_read_in_world_coordinates_without_changing_the_node(scene):
    sphere = phantom.sphere_mesh((0.0, 0.0, 0.0), 5.0, resolution=12)
    node = _model(scene, sphere)
    rotate_and_shift = [[0, -1, 0, 10.0], [1, 0, 0, 0], [0, 0, 1, -4.0], [0, 0, 0, 1]]
    node.SetAndObserveTransformNodeID(_linear_transform(scene, rotate_and_shift).GetID())
    before = numpy_support.vtk_to_numpy(node.GetPolyData().GetPoints().GetData()).copy()
    world_lps = points_of(adapters.polydata_from_model_node(node))
    matrix = np.array(rotate_and_shift, dtype=float)
    expected_ras = before @ matrix[:3, :3].T + matrix[:3, 3]
    np.testing.assert_allclose(world_lps, expected_ras * FLIP, atol=1e-5)
    np.testing.assert_array_equal(
        numpy_support.vtk_to_numpy(node.GetPolyData().GetPoints().GetData()), before
    )


def test_empty_model_is_refused(scene):
    node = scene.AddNewNodeByClass("vtkMRMLModelNode", "empty liver")
    with pytest.raises(InputError, match="empty liver"):
        adapters.polydata_from_model_node(node)
    with pytest.raises(InputError, match="no model selected"):
        adapters.polydata_from_model_node(None)


def test_output_node_under_a_transform_is_refused(scene):
    node = scene.AddNewNodeByClass("vtkMRMLModelNode", "resection")
    node.SetAndObserveTransformNodeID(_linear_transform(scene, np.eye(4).tolist()).GetID())
    with pytest.raises(InputError, match="move it out of the transform"):
        adapters.set_model_polydata(node, phantom.sphere_mesh((0, 0, 0), 1.0, resolution=8))


def _oblique_image():
    angle = np.deg2rad(25.0)
    direction = np.array(
        [[np.cos(angle), -np.sin(angle), 0.0], [np.sin(angle), np.cos(angle), 0.0], [0.0, 0.0, 1.0]]
    )
    image = sitk.Image([7, 5, 4], sitk.sitkInt16)
    image.SetSpacing((0.8, 1.5, 2.5))
    image.SetOrigin((12.0, -30.0, 45.0))
    image.SetDirection(tuple(direction.ravel()))
    array = np.arange(7 * 5 * 4, dtype=np.int16).reshape(4, 5, 7)
    result = sitk.GetImageFromArray(array)
    result.CopyInformation(image)
    return result


def test_volume_node_geometry_matches_simpleitk_in_ras(scene):
    image = _oblique_image()
    node = scene.AddNewNodeByClass("vtkMRMLScalarVolumeNode")
    adapters.update_volume_node_from_image(node, image)
    matrix = vtk.vtkMatrix4x4()
    node.GetIJKToRASMatrix(matrix)
    for index in [(0, 0, 0), (6, 4, 3), (2, 3, 1)]:
        ras = matrix.MultiplyPoint((*index, 1.0))[:3]
        lps = image.TransformIndexToPhysicalPoint(index)
        np.testing.assert_allclose(ras, np.array(lps) * FLIP, atol=1e-9)
    np.testing.assert_allclose(node.GetSpacing(), image.GetSpacing())
    voxels = numpy_support.vtk_to_numpy(node.GetImageData().GetPointData().GetScalars())
    np.testing.assert_array_equal(voxels, sitk.GetArrayFromImage(image).ravel())


def test_volume_node_round_trip_is_exact(scene):
    image = _oblique_image()
    node = scene.AddNewNodeByClass("vtkMRMLLabelMapVolumeNode")
    adapters.update_volume_node_from_image(node, image)
    back = adapters.image_from_volume_node(node)
    np.testing.assert_allclose(back.GetOrigin(), image.GetOrigin(), atol=1e-9)
    np.testing.assert_allclose(back.GetSpacing(), image.GetSpacing(), atol=1e-9)
    np.testing.assert_allclose(back.GetDirection(), image.GetDirection(), atol=1e-9)
    np.testing.assert_array_equal(sitk.GetArrayFromImage(back), sitk.GetArrayFromImage(image))


def test_volume_under_a_linear_transform_moves_its_origin(scene):
    image = _oblique_image()
    node = scene.AddNewNodeByClass("vtkMRMLScalarVolumeNode")
    adapters.update_volume_node_from_image(node, image)
    shift = [[1, 0, 0, 5.0], [0, 1, 0, 7.0], [0, 0, 1, -2.0], [0, 0, 0, 1]]
    node.SetAndObserveTransformNodeID(_linear_transform(scene, shift).GetID())
    moved = adapters.image_from_volume_node(node)
    expected = np.array(image.GetOrigin()) + np.array([5.0, 7.0, -2.0]) * FLIP
    np.testing.assert_allclose(moved.GetOrigin(), expected, atol=1e-9)


def test_volume_under_a_non_linear_transform_is_refused(scene):
    image = _oblique_image()
    node = scene.AddNewNodeByClass("vtkMRMLScalarVolumeNode", "CT")
    adapters.update_volume_node_from_image(node, image)
    warp = scene.AddNewNodeByClass("vtkMRMLTransformNode", "warp")
    spline = vtk.vtkThinPlateSplineTransform()
    source, target = vtk.vtkPoints(), vtk.vtkPoints()
    for point, offset in [
        ((0, 0, 0), (1, 0, 0)),
        ((50, 0, 0), (50, 2, 0)),
        ((0, 50, 0), (0, 50, 3)),
        ((0, 0, 50), (1, 1, 50)),
    ]:
        source.InsertNextPoint(point)
        target.InsertNextPoint(offset)
    spline.SetSourceLandmarks(source)
    spline.SetTargetLandmarks(target)
    spline.SetBasisToR()
    warp.SetAndObserveTransformToParent(spline)
    node.SetAndObserveTransformNodeID(warp.GetID())
    with pytest.raises(InputError, match="non-linear transform 'warp'"):
        adapters.image_from_volume_node(node)


def _segmentation_from_case(scene, case):
    node = scene.AddNewNodeByClass("vtkMRMLSegmentationNode")
    node.GetSegmentation().SetSourceRepresentationName("Closed surface")
    ras = {"liver": adapters._flip_polydata(case.liver, lambda p: p * FLIP)}
    liver_id = node.AddSegmentFromClosedSurfaceRepresentation(ras["liver"], "liver", [0.8, 0.3, 0.3])
    tumour_ids = [
        node.AddSegmentFromClosedSurfaceRepresentation(
            adapters._flip_polydata(tumour, lambda p: p * FLIP), f"tumour {i + 1}", [1.0, 1.0, 0.0]
        )
        for i, tumour in enumerate(case.tumours)
    ]
    return node, liver_id, tumour_ids


def test_segment_closed_surface_comes_back_in_lps(scene):
    case = phantom.ellipsoid_case(
        (40.0, 30.0, 25.0), (((10.0, -8.0, 5.0), 8.0),), resolution=48, vessels=False
    )
    node, liver_id, tumour_ids = _segmentation_from_case(scene, case)
    tumour = adapters.polydata_from_segment(node, tumour_ids[0])
    np.testing.assert_allclose(points_of(tumour).mean(axis=0), (10.0, -8.0, 5.0), atol=0.2)
    liver = adapters.polydata_from_segment(node, liver_id)
    assert enclosed_volume_mm3(liver) == pytest.approx(enclosed_volume_mm3(case.liver), rel=1e-6)


def test_segments_to_labelmap_keep_volumes_and_frame(scene):
    centre = np.array([12.0, -9.0, 6.0])  # asymmetric in x and y: a missed flip moves it
    case = phantom.ellipsoid_case((40.0, 30.0, 25.0), ((tuple(centre), 9.0),), resolution=64, vessels=False)
    node, liver_id, tumour_ids = _segmentation_from_case(scene, case)
    label = adapters.labelmap_from_segments(node, liver_id, tumour_ids)
    array = sitk.GetArrayFromImage(label)
    voxel_ml = np.prod(label.GetSpacing()) / 1000.0
    assert set(np.unique(array)) == {0, 1, 2}
    assert np.count_nonzero(array) * voxel_ml == pytest.approx(case.truth["liver_ml"], rel=0.03)
    assert np.count_nonzero(array == 2) * voxel_ml == pytest.approx(case.truth["tumour_ml"][0], rel=0.06)
    k, j, i = np.nonzero(array == 2)
    tumour_centre = np.array(
        [label.TransformContinuousIndexToPhysicalPoint(p) for p in np.c_[i, j, k].astype(float)]
    ).mean(axis=0)
    np.testing.assert_allclose(tumour_centre, centre, atol=0.5)


def test_unknown_segment_is_refused(scene):
    node = scene.AddNewNodeByClass("vtkMRMLSegmentationNode", "seg")
    with pytest.raises(InputError, match="no segment 'liver'"):
        adapters.segment_ids(node, ["liver"])


def test_mask_to_oriented_image_matches_the_image_geometry(scene):
    image = _oblique_image()
    mask = image > 60
    oriented = adapters.oriented_image_from_mask(mask)
    matrix = vtk.vtkMatrix4x4()
    oriented.GetImageToWorldMatrix(matrix)
    ras = matrix.MultiplyPoint((3, 2, 1, 1.0))[:3]
    np.testing.assert_allclose(
        ras, np.array(image.TransformIndexToPhysicalPoint((3, 2, 1))) * FLIP, atol=1e-9
    )
    voxels = numpy_support.vtk_to_numpy(oriented.GetPointData().GetScalars())
    np.testing.assert_array_equal(voxels, (sitk.GetArrayFromImage(image) > 60).ravel())


def test_line_endpoints_are_internal_then_external_in_lps(scene):
    line = scene.AddNewNodeByClass("vtkMRMLMarkupsLineNode")
    line.AddControlPoint(vtk.vtkVector3d(-1.0, -2.0, 3.0))  # RAS
    line.AddControlPoint(vtk.vtkVector3d(40.0, 50.0, 60.0))
    internal, external = adapters.line_endpoints(line)
    np.testing.assert_allclose(internal, (1.0, 2.0, 3.0))
    np.testing.assert_allclose(external, (-40.0, -50.0, 60.0))
    line.RemoveNthControlPoint(1)
    with pytest.raises(InputError, match="has 1 points"):
        adapters.line_endpoints(line)


def test_markups_under_a_transform_give_world_points(scene):
    curve = scene.AddNewNodeByClass("vtkMRMLMarkupsClosedCurveNode")
    adapters.set_markups_points(curve, [(1.0, 2.0, 3.0), (4.0, 5.0, 6.0), (7.0, 8.0, 10.0)])
    curve.SetAndObserveTransformNodeID(
        _linear_transform(scene, [[1, 0, 0, 10], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]).GetID()
    )
    points = adapters.points_from_markups(curve)
    # +10 mm along R is -10 mm along L.
    np.testing.assert_allclose(points[:, 0], [1.0 - 10, 4.0 - 10, 7.0 - 10])


def test_control_net_round_trip_and_labels(scene):
    net = np.random.default_rng(3).normal(size=(4, 4, 3)) * 30
    node = scene.AddNewNodeByClass("vtkMRMLMarkupsFiducialNode")
    adapters.set_control_net(node, net)
    assert node.GetNthControlPointLabel(1 * 4 + 2) == "P1,2"
    np.testing.assert_allclose(adapters.control_net_from_markups(node, (4, 4)), net, atol=1e-9)
    moved = net.copy()
    moved[2, 3] += (5.0, 0.0, -1.0)
    first_id = node.GetNthControlPointID(0)
    adapters.set_control_net(node, moved)
    assert node.GetNthControlPointID(0) == first_id  # moved in place, not recreated
    np.testing.assert_allclose(adapters.control_net_from_markups(node, (4, 4)), moved, atol=1e-9)
    with pytest.raises(InputError, match="needs 3 x 3"):
        adapters.control_net_from_markups(node, (3, 3))


def test_default_anterior_camera_gives_superior_up_and_posterior_direction(scene):
    camera = scene.AddNewNodeByClass("vtkMRMLCameraNode")
    camera.SetPosition(0.0, 500.0, 0.0)  # RAS: in front of the patient
    camera.SetFocalPoint(0.0, 0.0, 0.0)
    camera.SetViewUp(0.0, 0.0, 1.0)
    up, direction = adapters.camera_view_lps(camera)
    np.testing.assert_allclose(up, (0.0, 0.0, 1.0), atol=1e-12)  # superior
    np.testing.assert_allclose(direction, (0.0, 1.0, 0.0), atol=1e-12)  # LPS +y: posterior


def test_table_round_trip(scene):
    table = scene.AddNewNodeByClass("vtkMRMLTableNode")
    adapters.fill_table(table, [("Resected volume", 123.456789, "ml"), ("Remnant percentage", 71.25, "%")])
    assert adapters.table_rows(table) == {"Resected volume": 123.456789, "Remnant percentage": 71.25}
    assert table.GetColumnName(2) == "Unit"
