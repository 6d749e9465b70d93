"""The resections table on real MRML (slicer-core): add, edit, remove, rename and select
resections of one plan; the volumes are those of all resections together.

Oracles: :func:`liverplan.plan_resection` with ``resections=[...]`` on the same case (the
scene path goes through RAS markups and must give the same numbers), the plan's own
control-point edit (:meth:`ResectionPlan.with_control_point`) re-evaluated, analytic
ball-ball intersections, resected + remnant = total.
"""

from __future__ import annotations

import numpy as np
import pytest

from liverplan import InputError, phantom, plan_resection

from .conftest import slicer_or_skip

slicer = slicer_or_skip()
pytestmark = pytest.mark.slicer

from LiverResectionPlanningLib import adapters  # noqa: E402  (needs slicer)
from LiverResectionPlanningLib.resection_table import ResectionTableLogic  # noqa: E402
from LiverResectionPlanningLib.scene import ResectionPlanningSceneLogic  # noqa: E402

RADIUS_MM = 50.0
TUMOURS = (((28.0, 0.0, 0.0), 5.0), ((-28.0, 0.0, 0.0), 5.0))
OPTIONS = {"mesh_resolution": (60, 60), "grid": (30, 30)}


def sphere_spec(direction, name, tumour, centre_mm=60.0, radius_mm=40.0):
    direction = np.asarray(direction, dtype=np.float64)
    return dict(
        method="sphere", p_external=direction * centre_mm, p_internal=direction * (centre_mm - radius_mm),
        tumours=[tumour], name=name,
    )  # fmt: skip


SPECS = [sphere_spec((1, 0, 0), "right", 0), sphere_spec((-1, 0, 0), "left", 1)]


def lens_ml(big, small, distance):
    d, r, q = distance, small, big
    return np.pi * (q + r - d) ** 2 * (d * d + 2 * d * r - 3 * r * r + 2 * d * q + 6 * r * q - 3 * q * q) / (12 * d) / 1000


@pytest.fixture(scope="module")
def ball():
    return phantom.ellipsoid_case(
        semi_axes_mm=(RADIUS_MM,) * 3, tumours=TUMOURS, spacing_mm=1.0, resolution=96, vessels=False
    )


def _line(scene, spec):
    line = scene.AddNewNodeByClass("vtkMRMLMarkupsLineNode", spec["name"])
    adapters.set_markups_points(line, np.array([spec["p_internal"], spec["p_external"]]), ["P_I", "P_E"])
    return line


def assert_same_numbers(got, want):
    assert got.volumes["resected_ml"] == pytest.approx(want.volumes["resected_ml"], abs=1e-6)
    assert got.volumes["remnant_ml"] == pytest.approx(want.volumes["remnant_ml"], abs=1e-6)
    assert got.volumes.get("overlap_ml") == pytest.approx(want.volumes.get("overlap_ml"), abs=1e-6)
    assert len(got.resection_volumes) == len(want.resection_volumes)
    for a, b in zip(got.resection_volumes, want.resection_volumes):
        assert a["name"] == b["name"] and a["resected_voxels"] == b["resected_voxels"]
        np.testing.assert_allclose(a["margins_mm"], b["margins_mm"], atol=1e-4)
    np.testing.assert_allclose([m.min_mm for m in got.margins], [m.min_mm for m in want.margins], atol=1e-4)
    assert list(got.findings) == list(want.findings)


def test_two_resections_add_edit_remove_match_plan_resection(scene, ball):
    logic = ResectionPlanningSceneLogic(scene)
    table = ResectionTableLogic(logic)
    inputs = logic.add_case(ball, name="Ball")
    plan_nodes = table.create(inputs, **OPTIONS)
    case = logic.case_of(plan_nodes.plan_node)

    # Add two resections: the combined plan equals plan_resection with both specs.
    first = table.add_resection(plan_nodes, reference_line=_line(scene, SPECS[0]), tumours=[0], name="right")
    with pytest.raises(InputError):  # neither a line nor a curve
        table.add_resection(plan_nodes)
    second = table.add_resection(plan_nodes, reference_line=_line(scene, SPECS[1]), tumours=[1], name="left")
    both = table.plan_of(plan_nodes)
    want = plan_resection(case, resections=SPECS, **OPTIONS)
    assert_same_numbers(both, want)
    assert both.findings == () and len(both.resections) == 2
    total = both.volumes["resected_ml"] + both.volumes["remnant_ml"]
    assert total == pytest.approx(both.volumes["total_ml"], abs=1e-9)
    # Each sphere holds a lens of the ball (analytic): within 2 % at 1 mm voxels.
    for row in both.resection_volumes:
        assert row["resected_ml"] == pytest.approx(lens_ml(RADIUS_MM, 40.0, 60.0), rel=0.02)
    rows = table.rows(plan_nodes)
    assert [r.name for r in rows] == ["right", "left"] and [r.selected for r in rows] == [False, True]
    assert rows[0].colour != rows[1].colour and rows[0].tumours == (0,) and rows[1].tumours == (1,)
    # Each resection has its own surface model and net; the selected one is the live one.
    surfaces = [n.GetNodeReference("surface") for n in (first, second)]
    nets = [n.GetNodeReference("controlNet") for n in (first, second)]
    assert surfaces[0] is not surfaces[1] and all(s.GetPolyData().GetNumberOfPoints() > 0 for s in surfaces)
    assert [n.GetLocked() for n in nets] == [1, 0]
    assert [s.GetDisplayNode().GetScalarVisibility() for s in surfaces] == [0, 1]
    table.select(plan_nodes, 0)
    assert [n.GetLocked() for n in nets] == [0, 1]

    # Edit resection 1 ("left") in the scene: the same numbers as the plan's own edit.
    table.select(plan_nodes, 1)
    net = both.resections[1].surface.control_points
    moved = net[1, 1] + np.array([-6.0, 0.0, 0.0])
    evaluations = table.evaluations
    table.move_control_point(plan_nodes, 1, 1, 1, moved)  # observed: debounced, here at once
    assert table.evaluations == evaluations + 1
    edited = table.plan_of(plan_nodes)
    want_edit = want.with_control_point(1, 1, moved, resection=1).reevaluate(case)
    assert_same_numbers(edited, want_edit)
    assert edited.resection_volumes[1]["resected_ml"] != pytest.approx(both.resection_volumes[1]["resected_ml"])
    assert edited.resection_volumes[0]["resected_voxels"] == both.resection_volumes[0]["resected_voxels"]

    # Rename keeps the numbers; remove "right": tumour 1 is left in the remnant (a finding).
    table.rename_resection(plan_nodes, 1, "left lobe")
    assert table.plan_of(plan_nodes).resections[1].name == "left lobe"
    assert second.GetNodeReference("surface").GetName().endswith("left lobe surface")
    table.remove_resection(plan_nodes, 0)
    assert scene.GetNodeByID(first.GetID()) is None and scene.GetNodeByID(surfaces[0].GetID()) is None
    left = table.plan_of(plan_nodes)
    spec = dict(SPECS[1], name="left lobe")
    want_left = plan_resection(case, resections=[spec], **OPTIONS)
    want_left = want_left.with_control_point(1, 1, moved).reevaluate(case)
    assert_same_numbers(left, want_left)
    assert any("tumour 1" in f for f in left.findings)
    assert [r.name for r in table.rows(plan_nodes)] == ["left lobe"] and table.selected(plan_nodes) == 0
    # The plan node holds the combined plan JSON: it reads back to the same numbers.
    table._plans.clear()
    assert table.plan_of(plan_nodes).volumes["resected_ml"] == pytest.approx(left.volumes["resected_ml"])
    table.stop_observing()


def _add_slice_view(scene, name):
    """The slice node and composite node of one of Slicer's slice views (a bare scene
    has none; Slicer adds the orientation presets at startup and its layout makes them)."""
    slicer.vtkMRMLSliceNode.AddDefaultSliceOrientationPresets(scene)
    slice_node = scene.AddNewNodeByClass("vtkMRMLSliceNode")
    slice_node.SetLayoutName(name)
    composite = scene.AddNewNodeByClass("vtkMRMLSliceCompositeNode")
    composite.SetLayoutName(name)
    return slice_node, composite


def _line_length(line):
    points = adapters.points_from_markups(line)
    return float(np.linalg.norm(points[1] - points[0]))


def test_resectograms_follow_the_plan_and_the_selection(scene, ball):
    from LiverResectionPlanningLib.resectogram_view import RESECTOGRAM_VIEW

    slice_node, composite = _add_slice_view(scene, RESECTOGRAM_VIEW)
    logic = ResectionPlanningSceneLogic(scene, resectograms=True)
    table = ResectionTableLogic(logic)
    plan_nodes = table.create(logic.add_case(ball, name="Ball"), **OPTIONS)
    plan_node = plan_nodes.plan_node
    for spec in SPECS:
        table.add_resection(plan_nodes, reference_line=_line(scene, spec), tumours=spec["tumours"], name=spec["name"])
    assert plan_node.GetNumberOfNodeReferences("resectogram") == 2
    volumes = [plan_node.GetNthNodeReference("resectogram", i) for i in range(2)]
    lines = [plan_node.GetNthNodeReference("smallestMargin", i) for i in range(2)]
    assert composite.GetBackgroundVolumeID() == volumes[1].GetID()  # the selected resection's
    assert slice_node.GetOrientation() == "Axial"
    table.select(plan_nodes, 0)
    assert composite.GetBackgroundVolumeID() == volumes[0].GetID()
    # The line drawn in 3D joins the closest surface and tumour points: its length is the
    # resection's margin to its nearest tumour (the plan's exact margin, within a mesh step).
    plan = table.plan_of(plan_nodes)
    for index, line in enumerate(lines):
        nearest = min(plan.resection_volumes[index]["margins_mm"])
        assert _line_length(line) == pytest.approx(nearest, abs=0.5)
        assert _line_length(line) == pytest.approx(float(line.GetAttribute("LiverResectionPlanning.MarginMm")), abs=1e-3)
    # An edit that moves resection 2's surface towards its tumour: its image and line follow
    # (the same nodes, updated in place).
    before_length = _line_length(lines[1])
    before = adapters.points_from_markups(lines[1]).copy()
    table.select(plan_nodes, 1)
    net = plan.resections[1].surface.control_points
    centre = np.asarray(TUMOURS[1][0])
    for i in range(1, net.shape[0] - 1):
        for j in range(1, net.shape[1] - 1):
            table.move_control_point(plan_nodes, 1, i, j, net[i, j] + 0.1 * (centre - net[i, j]))
    assert plan_node.GetNthNodeReference("smallestMargin", 1) is lines[1]
    assert not np.allclose(adapters.points_from_markups(lines[1]), before)
    edited = table.plan_of(plan_nodes)
    assert _line_length(lines[1]) == pytest.approx(abs(min(edited.resection_volumes[1]["margins_mm"])), abs=0.5)
    assert _line_length(lines[1]) < before_length
    # Removing a resection removes its resectogram nodes.
    table.remove_resection(plan_nodes, 0)
    assert plan_node.GetNumberOfNodeReferences("resectogram") == 1
    assert scene.GetNodeByID(lines[1].GetID()) is None or plan_node.GetNthNodeReference("smallestMargin", 0) is not None
    table.stop_observing()


def test_a_single_plan_shows_its_resectogram(scene):
    from LiverResectionPlanningLib.resectogram_view import RESECTOGRAM_VIEW

    ball = phantom.ellipsoid_case(
        semi_axes_mm=(RADIUS_MM,) * 3, tumours=TUMOURS[:1], spacing_mm=1.5, resolution=64, vessels=False
    )
    _, composite = _add_slice_view(scene, RESECTOGRAM_VIEW)
    logic = ResectionPlanningSceneLogic(scene, resectograms=True)
    inputs = logic.add_case(ball, name="Ball")
    nodes = logic.create_plan(inputs, reference_line=_line(scene, SPECS[0]), **OPTIONS)
    volume = nodes.plan_node.GetNthNodeReference("resectogram", 0)
    assert volume is not None and composite.GetBackgroundVolumeID() == volume.GetID()
    line = nodes.plan_node.GetNthNodeReference("smallestMargin", 0)
    plan = logic.plan_of(nodes)
    assert _line_length(line) == pytest.approx(plan.margins[0].min_mm, abs=0.5)
    logic.stop_observing()


@pytest.mark.slow
@pytest.mark.data
def test_two_resections_on_the_real_case_in_the_scene(scene, case_a):
    """liver-case-a with a second, synthetic 6 mm tumour far from its own (as in
    Testing/core/test_resections.py): two resections from the table equal plan_resection
    with both, and each resection's smallest-margin line is its margin."""
    import dataclasses

    from liverplan.kernels.geometry import centre_of_mass
    from LiverResectionPlanningLib.resectogram_view import RESECTOGRAM_VIEW

    centre = np.array([-65.56, -94.35, -295.29])
    case = dataclasses.replace(case_a, tumours=[case_a.tumours[0], phantom.sphere_mesh(centre, 6.0, resolution=32)])
    _, composite = _add_slice_view(scene, RESECTOGRAM_VIEW)
    logic = ResectionPlanningSceneLogic(scene, resectograms=True)
    table = ResectionTableLogic(logic)
    plan_nodes = table.create(logic.add_case(case, name="liver-case-a"))
    in_scene = logic.case_of(plan_nodes.plan_node)
    # The scene numbers tumours in its own order: find the synthetic one.
    small = int(np.argmin([np.linalg.norm(centre_of_mass(t) - centre) for t in in_scene.tumours]))
    specs = [
        dict(method="sphere", tumours=[1 - small], name="segment 8", p_internal=np.array([-73.7895, -220.1495, -270.1202]),
             p_external=np.array([26.6927, -220.1495, -270.1202])),
        dict(method="sphere", tumours=[small], name="small", p_internal=np.array([-65.6, -110.14, -292.69]),
             p_external=np.array([-65.44, -49.95, -302.61])),
    ]  # fmt: skip
    for spec in specs:
        table.add_resection(plan_nodes, reference_line=_line(scene, spec), tumours=spec["tumours"], name=spec["name"])
    got = table.plan_of(plan_nodes)
    want = plan_resection(in_scene, resections=specs)
    assert_same_numbers(got, want)
    assert got.findings == () and got.volumes["overlap_ml"] >= 0.0
    assert 50.0 < got.resection_volumes[1]["resected_ml"] < 200.0
    plan_node = plan_nodes.plan_node
    assert composite.GetBackgroundVolumeID() == plan_node.GetNthNodeReference("resectogram", 1).GetID()
    for index in range(2):
        line = plan_node.GetNthNodeReference("smallestMargin", index)
        assert _line_length(line) == pytest.approx(min(got.resection_volumes[index]["margins_mm"]), abs=1.0)
    table.stop_observing()


def test_a_saved_scene_observes_its_resections_again(scene, ball, tmp_path):
    logic = ResectionPlanningSceneLogic(scene)
    table = ResectionTableLogic(logic)
    plan_nodes = table.create(logic.add_case(ball, name="Ball"), **OPTIONS)
    for spec, tumour in zip(SPECS, (0, 1)):
        table.add_resection(plan_nodes, reference_line=_line(scene, spec), tumours=[tumour], name=spec["name"])
    table.select(plan_nodes, 0)
    saved = table.plan_of(plan_nodes)
    logic.save_scene(tmp_path / "resections.mrml")
    table.stop_observing()
    logic.stop_observing()

    reopened = slicer.vtkMRMLScene()
    adapters.ensure_scene_support(reopened)
    reopened.SetURL(str(tmp_path / "resections.mrml"))
    assert reopened.Connect()
    restored_logic = ResectionPlanningSceneLogic(reopened)
    restored_table = ResectionTableLogic(restored_logic)
    (restored,) = restored_logic.plans_in_scene()
    restored_table.restore([restored])
    assert restored_table.selected(restored) == 0
    assert_same_numbers(restored_table.plan_of(restored), saved)

    # A drag of the selected resection's net in the reopened scene re-evaluates the plan,
    # as it did before saving; the locked one is not observed.
    moved = saved.resections[0].surface.control_points[1, 1] + np.array([6.0, 0.0, 0.0])
    restored_table.move_control_point(restored, 0, 1, 1, moved)
    assert restored_table.evaluations == 1
    want = saved.with_control_point(1, 1, moved, resection=0).reevaluate(restored_logic.case_of(restored.plan_node))
    assert_same_numbers(restored_table.plan_of(restored), want)
    restored_table.move_control_point(restored, 1, 1, 1, saved.resections[1].surface.control_points[1, 1] + 3.0)
    assert restored_table.evaluations == 1
    restored_table.stop_observing()
    restored_logic.stop_observing()
