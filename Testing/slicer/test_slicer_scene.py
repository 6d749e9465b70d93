"""The scene logic on real MRML (slicer-core wheel): a plan made from scene nodes equals
:func:`liverplan.plan_resection` on the same data, edits of the control net re-evaluate
it, frames are handled, and a saved scene restores the plan.

Oracles: plan_resection called directly on the LPS case (the scene path goes through RAS
nodes and must give identical numbers), analytic phantom volumes, the invariants
resected + remnant = total, and Slicer's own markups JSON writer and storage nodes.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import vtk
from vtk.util import numpy_support

import liverplan
from liverplan import phantom
from liverplan.cases.io import write_image, write_mesh
from liverplan.kernels.geometry import enclosed_volume_mm3, lines_of, points_of
from liverplan.stages.contour import initial_reference_points

from .conftest import slicer_or_skip

slicer = slicer_or_skip()
pytestmark = pytest.mark.slicer

from LiverResectionPlanningLib import adapters, display  # noqa: E402  (needs slicer)
from LiverResectionPlanningLib.scene import ResectionPlanningSceneLogic  # noqa: E402

# Coarse but complete plans, so each test takes about a second. Volumetry uses the
# phantom's analytic labelmap, shown in the scene as a labelmap volume.
OPTIONS = {"mesh_resolution": (60, 60), "grid": (30, 30)}
FLIP = np.array([-1.0, -1.0, 1.0])


@pytest.fixture(scope="module")
def asymmetric_case():
    """A liver off the origin with an off-centre tumour, on a 1.5 mm grid."""
    return phantom.ellipsoid_case(
        (60.0, 45.0, 40.0), (((36.0, -17.0, 12.0), 9.0),), center_mm=(14.0, -9.0, 6.0), spacing_mm=1.5,
        resolution=128,
    )  # fmt: skip


def _plan_in_scene(scene, case, **options):
    logic = ResectionPlanningSceneLogic(scene)
    inputs = logic.add_case(case, name="Phantom")
    line = logic.place_reference_points(case)
    nodes = logic.create_plan(inputs, reference_line=line, **{**OPTIONS, **options})
    return logic, inputs, line, nodes


def test_case_from_model_and_segment_nodes_is_the_case(scene, asymmetric_case):
    logic = ResectionPlanningSceneLogic(scene)
    inputs = logic.add_case(asymmetric_case)
    assert inputs["liver"].IsA("vtkMRMLModelNode") and inputs["vessels"].IsA("vtkMRMLSegmentationNode")
    case = logic.case_from_nodes(inputs["liver"], inputs["tumours"], inputs["vessels"])
    np.testing.assert_allclose(points_of(case.liver), points_of(asymmetric_case.liver), atol=1e-9)
    assert len(case.tumours) == 1
    # Splitting the tumour model into its parts renumbers the points: compare them as sets.
    got, want = (
        np.unique(points_of(t).round(9), axis=0) for t in (case.tumours[0], asymmetric_case.tumours[0])
    )
    np.testing.assert_allclose(got, want, atol=1e-9)
    assert enclosed_volume_mm3(case.tumours[0]) == pytest.approx(
        enclosed_volume_mm3(asymmetric_case.tumours[0])
    )
    assert set(case.vessels) == set(asymmetric_case.vessels)
    for name, mesh in asymmetric_case.vessels.items():
        np.testing.assert_allclose(points_of(case.vessels[name]), points_of(mesh), atol=1e-5)


def test_tumours_of_one_model_are_split_and_segments_select_the_liver(scene):
    case = phantom.ellipsoid_case(
        (60.0, 50.0, 40.0), (((20.0, 0.0, 0.0), 8.0), ((-25.0, 5.0, 0.0), 5.0)), resolution=48, vessels=False
    )
    logic = ResectionPlanningSceneLogic(scene)
    inputs = logic.add_case(case)
    from_models = logic.case_from_nodes(inputs["liver"], inputs["tumours"])
    centres = sorted(points_of(t).mean(axis=0)[0] for t in from_models.tumours)
    np.testing.assert_allclose(centres, [-25.0, 20.0], atol=0.1)
    segmentation = scene.AddNewNodeByClass("vtkMRMLSegmentationNode")
    segmentation.GetSegmentation().SetSourceRepresentationName("Closed surface")
    for name, mesh in [("liver", case.liver), ("tumour a", case.tumours[0]), ("tumour b", case.tumours[1])]:
        segmentation.AddSegmentFromClosedSurfaceRepresentation(adapters.ras_polydata(mesh), name, (1, 0, 0))
    from_segments = logic.case_from_nodes(segmentation, segmentation, liver_segment_id="liver")
    assert len(from_segments.tumours) == 2  # every segment but the liver
    np.testing.assert_allclose(points_of(from_segments.liver), points_of(case.liver), atol=1e-5)


def test_reference_points_follow_the_3d_camera(scene, asymmetric_case):
    logic = ResectionPlanningSceneLogic(scene)
    camera = scene.AddNewNodeByClass("vtkMRMLCameraNode")
    camera.SetFocalPoint(0.0, 0.0, 0.0)
    camera.SetViewUp(0.0, 0.0, 1.0)
    camera.SetPosition(500.0, 0.0, 0.0)  # RAS: at the patient's right, looking left
    line = logic.place_reference_points(asymmetric_case, camera_node=camera)
    expected = initial_reference_points(
        asymmetric_case.liver, asymmetric_case.tumours, view_up=(0, 0, 1), view_direction=(1, 0, 0)
    )
    np.testing.assert_allclose(adapters.line_endpoints(line), expected, atol=1e-9)
    anterior = logic.place_reference_points(asymmetric_case)
    assert not np.allclose(adapters.line_endpoints(anterior)[1], expected[1])


def test_margin_colours_red_below_yellow_in_band_green_beyond(scene):
    node = scene.AddNewNodeByClass("vtkMRMLProceduralColorNode")
    display.margin_color_table(node, 10.0, 2.0)
    function = node.GetColorTransferFunction()

    def colour(distance):
        return np.array(function.GetColor(distance))

    red, yellow, green = colour(5.0), colour(11.0), colour(20.0)
    assert red[0] > 0.8 and red[1] < 0.3  # red
    assert yellow[0] > 0.8 and yellow[1] > 0.7 and yellow[2] < 0.3  # yellow
    assert green[1] > green[0] and green[1] > green[2]  # green
    for distance in (0.01, 9.99):
        np.testing.assert_allclose(colour(distance), red, err_msg=f"{distance} mm")
    for distance in (10.0, 11.99):
        np.testing.assert_allclose(colour(distance), yellow, err_msg=f"{distance} mm")
    for distance in (12.0, 80.0):
        np.testing.assert_allclose(colour(distance), green, err_msg=f"{distance} mm")
    inside = colour(-1.0)
    assert inside[0] < red[0] and inside[1] < 0.1  # darker red inside a tumour


def test_control_polygon_has_the_rows_and_columns_of_the_net():
    net = np.arange(4 * 4 * 3, dtype=float).reshape(4, 4, 3)
    polygon = display.control_polygon(net)
    assert polygon.GetNumberOfLines() == 8 and polygon.GetNumberOfPoints() == 16
    index = np.arange(16).reshape(4, 4)
    lines = sorted(tuple(line) for line in lines_of(polygon))
    assert lines == sorted([tuple(row) for row in index] + [tuple(col) for col in index.T])
    np.testing.assert_array_equal(points_of(polygon), net.reshape(-1, 3))


def test_plan_in_scene_equals_plan_resection_on_the_lps_case(scene, asymmetric_case):
    logic, inputs, line, nodes = _plan_in_scene(scene, asymmetric_case)
    p_internal, p_external = adapters.line_endpoints(line)
    direct = liverplan.plan_resection(
        asymmetric_case, p_internal=p_internal, p_external=p_external, **OPTIONS
    )
    rows = adapters.table_rows(nodes.results_table)
    assert rows["Evaluated"] == 1.0
    for quantity, key in [("Resected volume", "resected_ml"), ("Remnant volume", "remnant_ml"),
                          ("Total liver volume", "total_ml"), ("Remnant percentage", "remnant_percent")]:  # fmt: skip
        assert rows[quantity] == pytest.approx(direct.volumes[key], rel=1e-9), quantity
    assert rows["Safety margin, tumour 1"] == pytest.approx(direct.margins[0].min_mm, rel=1e-9)
    assert rows["Resected volume"] + rows["Remnant volume"] == pytest.approx(
        rows["Total liver volume"], rel=1e-12
    )
    assert rows["Total liver volume"] == pytest.approx(asymmetric_case.truth["liver_ml"], rel=0.03)
    crossings = {k: v for k, v in rows.items() if k.startswith("Vessel crossing")}
    assert sorted(crossings.values()) == pytest.approx(sorted(c.calibre_mm for c in direct.vessel_contacts))
    # The surface model is the plan's mesh clipped to the liver (to its volumetry voxels),
    # shown in RAS with the margin distances: nothing of it lies more than a voxel outside.
    model = nodes.resection_model.GetPolyData()
    model_points = numpy_support.vtk_to_numpy(model.GetPoints().GetData()) * FLIP
    assert 0 < len(model_points) < direct.surface_mesh.GetNumberOfPoints()
    from liverplan.kernels.distance import ClosedSurface, exact_signed

    liver = ClosedSurface(asymmetric_case.liver, "liver")
    assert exact_signed(liver.distance, model_points).max() < 1.5 * np.sqrt(3)  # 1.5 mm voxels
    full = numpy_support.vtk_to_numpy(direct.surface_mesh.GetPointData().GetArray(display.MARGIN_ARRAY))
    shown = numpy_support.vtk_to_numpy(model.GetPointData().GetArray(display.MARGIN_ARRAY))
    kept = {tuple(p) for p in np.round(points_of(direct.surface_mesh), 6)}
    same = np.array([tuple(p) in kept for p in np.round(model_points, 6)])
    assert same.sum() > 0.8 * len(model_points)  # mostly the plan's own vertices, with their distances
    assert shown.min() >= full.min() - 1e-9 and shown.max() <= full.max() + 1e-9
    assert nodes.resection_model.GetDisplayNode().GetActiveScalarName() == display.MARGIN_ARRAY


def test_phantom_read_by_slicer_plans_like_the_lps_case(scene, asymmetric_case, tmp_path):
    """Meshes and labelmap written as files and read by Slicer's storage nodes (which turn the
    files' LPS into RAS), reference points typed in RAS: the plan's volumes and its LPS
    geometry equal plan_resection on the case itself."""
    case = asymmetric_case
    write_mesh(case.liver, tmp_path / "liver.vtk")
    write_mesh(case.tumours[0], tmp_path / "tumour.vtk")
    write_image(case.liver_label, tmp_path / "label.nrrd")
    nodes = {}
    for role, file_name, node_class, storage_class in [
        ("liver", "liver.vtk", "vtkMRMLModelNode", "vtkMRMLModelStorageNode"),
        ("tumours", "tumour.vtk", "vtkMRMLModelNode", "vtkMRMLModelStorageNode"),
        ("labelmap", "label.nrrd", "vtkMRMLLabelMapVolumeNode", "vtkMRMLVolumeArchetypeStorageNode"),
    ]:
        node = scene.AddNewNodeByClass(node_class, role)
        storage = scene.AddNewNodeByClass(storage_class)
        storage.SetFileName(str(tmp_path / file_name))
        node.SetAndObserveStorageNodeID(storage.GetID())
        assert storage.ReadData(node), file_name
        nodes[role] = node
    p_internal, p_external = initial_reference_points(case.liver, case.tumours)
    line = scene.AddNewNodeByClass("vtkMRMLMarkupsLineNode")
    for point in (p_internal, p_external):
        line.AddControlPoint(vtk.vtkVector3d(*(point * FLIP)))  # LPS -> RAS by hand
    logic = ResectionPlanningSceneLogic(scene)
    plan_nodes = logic.create_plan(nodes, reference_line=line, **OPTIONS)
    in_scene = logic.plan_of(plan_nodes)
    direct = liverplan.plan_resection(case, p_internal=p_internal, p_external=p_external, **OPTIONS)
    for key in ("resected_ml", "remnant_ml", "total_ml"):
        assert in_scene.volumes[key] == pytest.approx(direct.volumes[key], rel=1e-9), key
    np.testing.assert_allclose(in_scene.contour_points, direct.contour_points, atol=1e-6)
    np.testing.assert_allclose(in_scene.surface.control_points, direct.surface.control_points, atol=1e-6)
    assert in_scene.margins[0].min_mm == pytest.approx(direct.margins[0].min_mm, abs=1e-6)


def test_output_nodes_have_the_expected_classes(scene, asymmetric_case):
    _, _, _, nodes = _plan_in_scene(scene, asymmetric_case)
    expected = {
        "plan_node": "vtkMRMLTextNode",
        "resection_model": "vtkMRMLModelNode",
        "contour_model": "vtkMRMLModelNode",
        "control_net": "vtkMRMLMarkupsFiducialNode",
        "control_polygon": "vtkMRMLModelNode",
        "results_table": "vtkMRMLTableNode",
        "result_segmentation": "vtkMRMLSegmentationNode",
        "margin_colors": "vtkMRMLProceduralColorNode",
    }
    for field, class_name in expected.items():
        assert getattr(nodes, field).GetClassName() == class_name, field
    assert nodes.control_net.GetNumberOfControlPoints() == 16
    assert nodes.contour_model.GetPolyData().GetNumberOfLines() == 1


def test_resected_and_remnant_segments_hold_the_volumes(scene, asymmetric_case):
    _, _, _, nodes = _plan_in_scene(scene, asymmetric_case)
    rows = adapters.table_rows(nodes.results_table)
    for segment_id, quantity in [("Resected", "Resected volume"), ("Remnant", "Remnant volume")]:
        oriented = slicer.vtkOrientedImageData()
        assert nodes.result_segmentation.GetBinaryLabelmapRepresentation(segment_id, oriented)
        voxels = np.count_nonzero(numpy_support.vtk_to_numpy(oriented.GetPointData().GetScalars()))
        matrix = vtk.vtkMatrix4x4()
        oriented.GetImageToWorldMatrix(matrix)  # directions times spacing
        voxel_mm3 = abs(np.linalg.det([[matrix.GetElement(i, j) for j in range(3)] for i in range(3)]))
        assert voxels * voxel_mm3 / 1000.0 == pytest.approx(rows[quantity], rel=1e-9), segment_id


def test_moving_a_control_point_reevaluates_once_after_several_drag_events(scene, asymmetric_case):
    queued = []
    logic = ResectionPlanningSceneLogic(scene, schedule=lambda delay_ms, callback: queued.append(callback))
    inputs = logic.add_case(asymmetric_case)
    line = logic.place_reference_points(asymmetric_case)
    nodes = logic.create_plan(inputs, reference_line=line, **OPTIONS)
    before = adapters.table_rows(nodes.results_table)
    before_points = numpy_support.vtk_to_numpy(
        nodes.resection_model.GetPolyData().GetPoints().GetData()
    ).copy()
    plan = logic.plan_of(nodes)
    point = plan.surface.control_points[1, 2]
    _, p_external = adapters.line_endpoints(line)
    away = (point - p_external) / np.linalg.norm(point - p_external)
    for step in (4.0, 8.0, 12.0):  # a drag: several point-modified events
        logic.move_control_point(nodes, 1, 2, point + step * away)
    # Each move restarts the wait; only the last move's callback evaluates.
    assert len(queued) == 3 and logic.evaluations == 0 and logic.previews == 3
    for callback in queued:
        callback()
    assert logic.evaluations == logic.full_evaluations == 1
    after = adapters.table_rows(nodes.results_table)
    direct = plan.with_control_point(1, 2, point + 12.0 * away).reevaluate(logic.case_of(nodes))
    assert after["Resected volume"] == pytest.approx(direct.volumes["resected_ml"], rel=1e-9)
    assert after["Resected volume"] > before["Resected volume"] + 1.0  # the cap grew away from the tumour
    moved = numpy_support.vtk_to_numpy(nodes.resection_model.GetPolyData().GetPoints().GetData())
    assert np.abs(moved - before_points).max() > 1.0
    np.testing.assert_allclose(logic.plan_of(nodes).surface.control_points[1, 2], point + 12.0 * away)


def test_without_live_update_an_edit_shows_the_surface_and_marks_results_stale(scene, asymmetric_case):
    logic, _, line, nodes = _plan_in_scene(scene, asymmetric_case)
    logic.set_live_update(nodes, False)
    point = logic.plan_of(nodes).surface.control_points[2, 1]
    logic.move_control_point(nodes, 2, 1, point + (0.0, 0.0, 6.0))
    assert adapters.table_rows(nodes.results_table)["Evaluated"] == 0.0
    assert not logic.plan_of(nodes).evaluated
    plan = logic.reevaluate(nodes)
    assert plan.evaluated and adapters.table_rows(nodes.results_table)["Evaluated"] == 1.0


def test_saved_scene_restores_the_plan_and_can_reevaluate_it(scene, asymmetric_case, tmp_path):
    logic, _, _, nodes = _plan_in_scene(scene, asymmetric_case)
    original = logic.plan_of(nodes)
    rows = adapters.table_rows(nodes.results_table)
    logic.save_scene(tmp_path / "plan-scene.mrml")
    reopened = slicer.vtkMRMLScene()
    adapters.ensure_scene_support(reopened)
    reopened.SetURL(str(tmp_path / "plan-scene.mrml"))
    assert reopened.Connect()
    restored_logic = ResectionPlanningSceneLogic(reopened)
    (restored,) = restored_logic.plans_in_scene()
    plan = restored_logic.plan_of(restored)
    assert plan.volumes == original.volumes  # the JSON keeps full precision
    np.testing.assert_allclose(plan.surface.control_points, original.surface.control_points)
    np.testing.assert_allclose(
        adapters.control_net_from_markups(restored.control_net, (4, 4)),
        original.surface.control_points,
        atol=1e-6,
    )
    assert adapters.table_rows(restored.results_table) == pytest.approx(rows)
    again = restored_logic.reevaluate(restored)  # the inputs were restored too
    assert again.volumes["resected_ml"] == pytest.approx(original.volumes["resected_ml"], rel=1e-6)


def test_markups_json_of_the_control_net_is_valid_slicer_markups(scene, asymmetric_case, tmp_path):
    logic, _, _, nodes = _plan_in_scene(scene, asymmetric_case)
    logic.save_scene(tmp_path / "scene.mrml")
    document = json.loads(open(nodes.control_net.GetStorageNode().GetFileName()).read())
    assert "markups-schema" in document["@schema"]
    (markup,) = document["markups"]
    assert markup["type"] in {"Fiducial", "Line", "Angle", "Curve", "ClosedCurve", "Plane", "ROI"}
    assert markup["coordinateSystem"] in {"LPS", "RAS"} and markup["coordinateUnits"] in {"mm", "um"}
    assert isinstance(markup["locked"], bool) and isinstance(markup["fixedNumberOfControlPoints"], bool)
    points = markup["controlPoints"]
    assert len(points) == 16
    for point in points:
        assert len(point["position"]) == 3 and all(isinstance(v, (int, float)) for v in point["position"])
        assert point["positionStatus"] in {"defined", "preview", "undefined"}
    positions = np.array([p["position"] for p in points])
    if markup["coordinateSystem"] == "RAS":
        positions = positions * FLIP
    np.testing.assert_allclose(
        positions.reshape(4, 4, 3), logic.plan_of(nodes).surface.control_points, atol=1e-4
    )


def test_failed_reevaluation_is_reported_not_shown_as_a_number(scene, asymmetric_case):
    messages = []
    logic = ResectionPlanningSceneLogic(scene, on_error=messages.append)
    inputs = logic.add_case(asymmetric_case)
    line = logic.place_reference_points(asymmetric_case)
    nodes = logic.create_plan(inputs, reference_line=line, **OPTIONS)
    net = logic.plan_of(nodes).surface.control_points
    # Fold a boundary row of the net far outside the liver: the surface no longer separates it.
    for j in range(4):
        logic.move_control_point(nodes, 0, j, net[0, j] + (0.0, 0.0, 400.0))
    assert messages, "the failure was not reported"
    assert adapters.table_rows(nodes.results_table)["Evaluated"] == 0.0
    assert "Resected volume" not in adapters.table_rows(nodes.results_table)
    assert nodes.plan_node.GetAttribute("LiverResectionPlanning.LastError")


def _load_models(scene, folder, files: dict) -> dict:
    """Model nodes read by Slicer's own storage node (files are LPS, nodes RAS)."""
    loaded = {}
    for role, file_name in files.items():
        node = scene.AddNewNodeByClass("vtkMRMLModelNode", role)
        storage = scene.AddNewNodeByClass("vtkMRMLModelStorageNode")
        storage.SetFileName(str(folder / file_name))
        node.SetAndObserveStorageNodeID(storage.GetID())
        assert storage.ReadData(node), file_name
        loaded[role] = node
    return loaded


CASE_A_FILES = {"liver": "liver.vtk", "tumours": "liver_tumours.vtk"}


@pytest.mark.data
def test_real_liver_read_by_slicer_is_the_case_liverplan_reads(scene, case_a_dir, case_a):
    logic = ResectionPlanningSceneLogic(scene)
    loaded = _load_models(scene, case_a_dir, CASE_A_FILES)
    case = logic.case_from_nodes(loaded["liver"], loaded["tumours"])
    # liverplan's reader drops the liver's zero-volume slivers; Slicer keeps the file as it is.
    assert enclosed_volume_mm3(case.liver) == pytest.approx(enclosed_volume_mm3(case_a.liver), rel=1e-9)
    np.testing.assert_allclose(case.liver.GetBounds(), case_a.liver.GetBounds(), atol=1e-4)
    assert len(case.tumours) == len(case_a.tumours) == 1
    assert enclosed_volume_mm3(case.tumours[0]) == pytest.approx(
        enclosed_volume_mm3(case_a.tumours[0]), rel=1e-9
    )
    line = logic.place_reference_points(case)
    expected = initial_reference_points(case_a.liver, case_a.tumours)
    np.testing.assert_allclose(adapters.line_endpoints(line), expected, atol=1e-4)


# Run in a child process: a crash in native code then fails this test instead of ending the
# whole test run. It prints the outcome of the scene path and of plan_resection.
_REAL_CASE_SCRIPT = """
import json, sys
from pathlib import Path
import slicer, liverplan
from LiverResectionPlanningLib import adapters
from LiverResectionPlanningLib.scene import ResectionPlanningSceneLogic
folder, options = Path(sys.argv[1]), json.loads(sys.argv[2])
scene = slicer.vtkMRMLScene()
logic = ResectionPlanningSceneLogic(scene)
loaded = {}
for role, name in (("liver", "liver.vtk"), ("tumours", "liver_tumours.vtk")):
    node = scene.AddNewNodeByClass("vtkMRMLModelNode", role)
    storage = scene.AddNewNodeByClass("vtkMRMLModelStorageNode")
    storage.SetFileName(str(folder / name))
    node.SetAndObserveStorageNodeID(storage.GetID())
    storage.ReadData(node)
    loaded[role] = node
case = logic.case_from_nodes(loaded["liver"], loaded["tumours"])
line = logic.place_reference_points(case)
# The paper's placement cuts this large, central tumour; move P_E to 60 mm from the
# tumour's centre along the same direction and make the sphere hold the tumour with a
# 10 mm margin (the sphere of Testing/core/test_cli.py), as a surgeon would drag it.
import numpy as np
from liverplan import geometry
p_internal, p_external = adapters.line_endpoints(line)
centre = geometry.centre_of_mass(case.tumours[0])
direction = (p_external - centre) / np.linalg.norm(p_external - centre)
p_external = centre + 60.0 * direction
radius = np.linalg.norm(geometry.points_of(case.tumours[0]) - p_external, axis=1).max() + 10.0
adapters.set_markups_points(line, np.array([p_external - radius * direction, p_external]), ["P_I", "P_E"])
outcome = {}
try:
    nodes = logic.create_plan(loaded, reference_line=line, **options)
    outcome["scene"] = adapters.table_rows(nodes.results_table)
except liverplan.LiverPlanError as exc:
    outcome["scene"] = {"error": type(exc).__name__, "message": str(exc)}
outcome["plans_left"] = sum(
    1 for i in range(scene.GetNumberOfNodes())
    if scene.GetNthNode(i).GetAttribute("LiverResectionPlanning.Role") == "Plan"
)
p_internal, p_external = adapters.line_endpoints(line)
try:
    direct = liverplan.plan_resection(case, p_internal=p_internal, p_external=p_external, **options)
    outcome["direct"] = {"volumes": direct.volumes, "margin_mm": direct.margins[0].min_mm}
except liverplan.LiverPlanError as exc:
    outcome["direct"] = {"error": type(exc).__name__, "message": str(exc)}
print(json.dumps(outcome))
"""


@pytest.mark.data
@pytest.mark.slow
def test_real_liver_plan_in_scene_gives_what_plan_resection_gives(case_a_dir):
    import os
    import subprocess
    import sys
    from pathlib import Path

    options = {**OPTIONS, "spacing_mm": 2.0, "power": 0.99}
    module_dir = Path(__file__).resolve().parents[2] / "LiverResectionPlanning"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(module_dir), os.environ.get("PYTHONPATH", "")])}
    result = subprocess.run(
        [sys.executable, "-c", _REAL_CASE_SCRIPT, str(case_a_dir), json.dumps(options)],
        capture_output=True, text=True, encoding="utf-8", env=env, timeout=300,
    )  # fmt: skip
    assert result.returncode == 0, (
        f"planning liver-case-a crashed (exit {result.returncode}):\n{result.stderr[-3000:]}"
    )
    outcome = json.loads(result.stdout.strip().splitlines()[-1])
    scene_result, direct = outcome["scene"], outcome["direct"]
    assert "error" not in direct, direct
    assert "error" not in scene_result, scene_result
    assert outcome["plans_left"] == 1
    assert scene_result["Resected volume"] == pytest.approx(direct["volumes"]["resected_ml"], rel=1e-9)
    assert scene_result["Remnant volume"] == pytest.approx(direct["volumes"]["remnant_ml"], rel=1e-9)
    assert scene_result["Safety margin, tumour 1"] == pytest.approx(direct["margin_mm"], rel=1e-9)


def test_curve_method_plans_from_the_closed_curve_node(scene, asymmetric_case):
    logic = ResectionPlanningSceneLogic(scene)
    inputs = logic.add_case(asymmetric_case)
    # A curve drawn around the liver in the plane x = 24 mm (LPS), 3 mm from the tumour,
    # typed in RAS; the plan resects the ellipsoid's cap beyond that plane.
    centre, (a, b, c) = np.array([14.0, -9.0, 6.0]), (60.0, 45.0, 40.0)
    height = 24.0 - centre[0]
    shrink = np.sqrt(1 - (height / a) ** 2)
    angles = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    drawn = np.c_[
        np.full(12, 24.0), centre[1] + b * shrink * np.cos(angles), centre[2] + c * shrink * np.sin(angles)
    ]
    curve = scene.AddNewNodeByClass("vtkMRMLMarkupsClosedCurveNode")
    for point in drawn:
        curve.AddControlPoint(vtk.vtkVector3d(*(point * FLIP)))
    nodes = logic.create_plan(inputs, closed_curve=curve, method="curve", **OPTIONS)
    rows = adapters.table_rows(nodes.results_table)
    cap_ml = np.pi * b * c * (a - height) ** 2 * (2 * a + height) / (3 * a**2) / 1000.0  # ellipsoid cap
    assert rows["Resected volume"] == pytest.approx(cap_ml, rel=0.02)
    assert rows["Safety margin, tumour 1"] == pytest.approx(36.0 - 9.0 - 24.0, abs=0.3)
    direct = liverplan.plan_resection(asymmetric_case, method="curve", control_points=drawn, **OPTIONS)
    assert rows["Resected volume"] == pytest.approx(direct.volumes["resected_ml"], rel=1e-9)
    np.testing.assert_allclose(logic.plan_of(nodes).curve_points, drawn, atol=1e-9)
    with pytest.raises(liverplan.InputError, match="closed curve"):
        logic.create_plan(inputs, method="curve", **OPTIONS)


def test_dragging_a_reference_point_replans_when_live(scene, asymmetric_case):
    queued = []
    logic = ResectionPlanningSceneLogic(scene, schedule=lambda delay_ms, callback: queued.append(callback))
    inputs = logic.add_case(asymmetric_case)
    line = logic.place_reference_points(asymmetric_case)
    nodes = logic.create_plan(inputs, reference_line=line, **OPTIONS)
    p_internal, p_external = adapters.line_endpoints(line)
    closer = p_internal + 0.9 * (p_external - p_internal)  # nothing changes until the timer fires
    adapters.set_markups_points(line, [p_internal, closer])
    assert len(queued) == 1
    queued.pop()()
    plan = logic.plan_of(nodes)
    np.testing.assert_allclose(plan.p_external, closer, atol=1e-9)
    direct = liverplan.plan_resection(asymmetric_case, p_internal=p_internal, p_external=closer, **OPTIONS)
    assert adapters.table_rows(nodes.results_table)["Resected volume"] == pytest.approx(
        direct.volumes["resected_ml"], rel=1e-9
    )
    logic.set_live_update(nodes, False)  # without live update, moving the points waits
    adapters.set_markups_points(line, [p_internal, p_external])
    assert queued == []


def test_plan_file_saved_from_the_scene_loads_into_another_scene(scene, asymmetric_case, tmp_path):
    logic, _, _, nodes = _plan_in_scene(scene, asymmetric_case)
    point = logic.plan_of(nodes).surface.control_points[1, 2]
    _, p_external = adapters.line_endpoints(nodes.plan_node.GetNodeReference("referenceLine"))
    moved = point + 8.0 * (point - p_external) / np.linalg.norm(point - p_external)
    logic.set_live_update(nodes, False)
    logic.move_control_point(nodes, 1, 2, moved)  # an edit not yet evaluated
    logic.save_plan(nodes, tmp_path / "plan.json")
    other = slicer.vtkMRMLScene()
    other_logic = ResectionPlanningSceneLogic(other)
    inputs = other_logic.add_case(asymmetric_case)
    loaded = other_logic.load_plan(tmp_path / "plan.json", inputs)
    plan = other_logic.plan_of(loaded)
    np.testing.assert_allclose(plan.surface.control_points[1, 2], moved)
    direct = logic.reevaluate(nodes)  # the same edit evaluated in the first scene
    assert plan.volumes == direct.volumes
    assert adapters.table_rows(loaded.results_table)["Evaluated"] == 1.0


def test_export_report_writes_the_plan_folder(scene, asymmetric_case, tmp_path):
    logic, _, _, nodes = _plan_in_scene(scene, asymmetric_case)
    written = logic.export_report(nodes, tmp_path / "report", render=False)
    for name in (
        "plan.json",
        "resection_surface.vtp",
        "contour.vtp",
        "resected.nrrd",
        "remnant.nrrd",
        "report.html",
    ):
        assert name in written and written[name].is_file(), name
    again = liverplan.ResectionPlan.from_json(written["plan.json"])
    assert again.volumes == logic.plan_of(nodes).volumes


def test_closing_the_scene_forgets_its_plans(scene, asymmetric_case):
    queued = []
    logic = ResectionPlanningSceneLogic(scene, schedule=lambda delay_ms, callback: queued.append(callback))
    inputs = logic.add_case(asymmetric_case)
    line = logic.place_reference_points(asymmetric_case)
    nodes = logic.create_plan(inputs, reference_line=line, **OPTIONS)
    logic.move_control_point(nodes, 1, 1, logic.plan_of(nodes).surface.control_points[1, 1] + 1.0)
    plan_id = nodes.plan_node.GetID()
    scene.Clear(0)
    for callback in queued:  # a timer firing after the close does nothing
        callback()
    assert logic.evaluations == 0
    # IDs are reused after a close: a new plan with the old ID is observed and planned afresh.
    inputs = logic.add_case(asymmetric_case)
    line = logic.place_reference_points(asymmetric_case)
    queued.clear()
    nodes = logic.create_plan(inputs, reference_line=line, **OPTIONS)
    assert nodes.plan_node.GetID() == plan_id
    logic.move_control_point(nodes, 1, 1, logic.plan_of(nodes).surface.control_points[1, 1] + 1.0)
    assert len(queued) == 1


def test_the_drag_preview_is_built_with_the_plan_not_at_the_first_move(scene, asymmetric_case):
    """Creating a plan builds its drag preview; the moves of a drag, and of the next drag
    after the evaluation, reuse it and its tumour distance fields, and show the exact risk
    classes below the threshold."""
    from liverplan import margins
    from liverplan import preview as core_preview

    queued = []
    logic = ResectionPlanningSceneLogic(scene, schedule=lambda delay_ms, callback: queued.append(callback))
    inputs = logic.add_case(asymmetric_case)
    line = logic.place_reference_points(asymmetric_case)
    nodes = logic.create_plan(inputs, reference_line=line, **OPTIONS)
    assert logic._previews.builds == 1
    fields = dict(core_preview._fields)
    assert fields  # the tumour's distance field exists before any move
    plan = logic.plan_of(nodes)
    point = plan.surface.control_points[1, 2]
    _, p_external = adapters.line_endpoints(line)
    away = (point - p_external) / np.linalg.norm(point - p_external)
    for drag in range(2):
        for step in (3.0, 6.0):
            logic.move_control_point(nodes, 1, 2, point + (step + 6.0 * drag) * away)
            assert logic._previews.builds == 1
            assert core_preview._fields.keys() == fields.keys()
            assert all(core_preview._fields[key][1] is fields[key][1] for key in fields)
        # What the model shows is the preview of the moved surface, classed as the exact map.
        moved = plan.with_control_point(1, 2, point + (6.0 + 6.0 * drag) * away).surface
        exact = margins.margin_map(moved.mesh((60, 60)), logic.case_of(nodes).tumours, threshold_mm=10.0)
        shown = nodes.resection_model.GetPolyData().GetPointData()
        risk = numpy_support.vtk_to_numpy(shown.GetArray("MarginRisk"))
        exact_risk = numpy_support.vtk_to_numpy(exact.GetPointData().GetArray("MarginRisk"))
        below = exact_risk >= 2
        assert below.any() and np.array_equal(risk >= 2, below)
        for callback in queued:
            callback()
        queued.clear()
        assert logic.full_evaluations == drag + 1 and logic._previews.builds == 1


def test_a_reference_point_move_previews_the_refitted_surface_with_the_built_preview(scene, asymmetric_case):
    queued = []
    logic = ResectionPlanningSceneLogic(scene, schedule=lambda delay_ms, callback: queued.append(callback))
    inputs = logic.add_case(asymmetric_case)
    line = logic.place_reference_points(asymmetric_case)
    nodes = logic.create_plan(inputs, reference_line=line, **OPTIONS)
    assert logic._previews.builds == 1
    p_internal, p_external = adapters.line_endpoints(line)
    closer = p_internal + 0.9 * (p_external - p_internal)
    adapters.set_markups_points(line, [p_internal, closer])
    assert logic.previews == 1 and logic._previews.builds == 1 and len(queued) == 1
    # The model shows the surface plan_resection fits to the moved points (not yet evaluated).
    direct = liverplan.plan_resection(
        asymmetric_case, p_internal=p_internal, p_external=closer, evaluate=False, **OPTIONS
    )
    expected = points_of(direct.surface.mesh((60, 60))) * FLIP
    shown = numpy_support.vtk_to_numpy(nodes.resection_model.GetPolyData().GetPoints().GetData())
    np.testing.assert_allclose(shown, expected, atol=1e-6)
    assert nodes.resection_model.GetPolyData().GetPointData().GetArray("MarginRisk") is not None
