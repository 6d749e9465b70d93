"""``LiverResectionPlanning.py`` loaded the way Slicer loads it, on Slicer v5.10.0 and v5.12.3.

Slicer's own ``parameterNodeWrapper`` and ``ScriptedLoadableModule.py`` (``../shared/slicer-python``
beside the repository) run on the slicer-core MRML (see :mod:`Testing.slicer.framework`). Only
Qt/CTK classes are stand-ins (empty widget classes, a ``slicer.app`` that processes no
events, and in the widget test the panel's widgets, among them a segment selector that makes
its automatic first pick as Slicer's does): the parameter node, the scene, the Logic, the
widget's own methods and the module's ScriptedLoadableModuleTest are real. Oracles: the wrapper's own defaults and serialisation (a saved and reopened scene),
:func:`liverplan.plan_resection` on the same case, and the widget's own calls of the Logic
(read from the module's source).
"""

from __future__ import annotations

import ast
import gc

import numpy as np
import pytest

from .conftest import slicer_or_skip
from .framework import MODULE_FILE, VERSIONS, framework_folder, load, unload

slicer = slicer_or_skip()
pytestmark = pytest.mark.slicer

from LiverResectionPlanningLib import adapters  # noqa: E402  (needs slicer)
from LiverResectionPlanningLib.scene import ResectionPlanningSceneLogic  # noqa: E402

OPTIONS = {"gridSize": 30, "voxelSizeMm": 1.5}


def new_scene():
    """An empty scene set up as Slicer's own (selection node, storage classes, converters)."""
    scene = slicer.vtkMRMLScene()
    selection = slicer.vtkMRMLSelectionNode()
    selection.SetSingletonTag("Singleton")
    scene.AddNode(selection)
    adapters.ensure_scene_support(scene)
    return scene


@pytest.fixture(scope="module", params=VERSIONS)
def module(request):
    """The module file loaded on Slicer's framework of one version (skips without it)."""
    if framework_folder(request.param) is None:
        pytest.skip(f"Slicer's framework files {request.param} are not in ../shared/slicer-python")
    loaded = load(request.param, new_scene())
    yield loaded
    unload()


@pytest.fixture
def scene(module):
    """A fresh ``slicer.mrmlScene`` for each test."""
    slicer.mrmlScene = new_scene()
    yield slicer.mrmlScene
    # The logics of the test observe its scenes: stop them before the scenes go, as Slicer
    # does when a module is unloaded (cleanup), so no observer outlives its scene.
    for logic in gc.get_objects():
        if isinstance(logic, ResectionPlanningSceneLogic):
            logic.stop_observing()
    slicer.mrmlScene.Clear(1)


def panel_calls() -> set[str]:
    """Names of the Logic methods the widget calls (``self.logic.<name>(...)``)."""
    tree = ast.parse(MODULE_FILE.read_text(encoding="utf-8"))
    widget = next(n for n in tree.body if isinstance(n, ast.ClassDef) and n.name.endswith("Widget"))
    return {
        n.func.attr
        for n in ast.walk(widget)
        if isinstance(n, ast.Call) and isinstance(n.func, ast.Attribute) and ast.unparse(n.func.value) == "self.logic"
    }


class Recorder:
    """The real Logic, recording which of its methods were called."""

    def __init__(self, logic):
        self.logic, self.called = logic, set()

    def __getattr__(self, name):
        value = getattr(self.logic, name)
        if callable(value):
            self.called.add(name)
        return value


def queue_timer():
    queued = []
    return queued, lambda delay_ms, callback: queued.append(callback)


def test_module_imports_and_declares_accepted_metadata(module):
    class Parent:  # a qSlicerScriptedLoadableModule stand-in: what the module sets on it
        path = str(MODULE_FILE)

    parent = Parent()
    module.LiverResectionPlanning(parent)
    assert parent.categories in (["Planning"], ["IGT"])
    assert all("(" in c and c.endswith(")") for c in parent.contributors), parent.contributors
    assert "https://" in parent.helpText and "user_guide" in parent.helpText
    assert slicer.selfTests["LiverResectionPlanning"]  # registered for Slicer's SelfTests
    (signal, register), = slicer.app.connections
    assert signal == "startupCompleted()"
    assert register() is False  # no Sample Data module here: the panel's button offers the phantom


def test_sample_data_downloader_builds_the_phantom(module, scene):
    from LiverResectionPlanningLib.sampledata import load_phantom

    nodes = load_phantom(object())  # what Sample Data's button calls with its source
    assert nodes["liver"].GetScene() is scene and nodes["vessels"].IsA("vtkMRMLSegmentationNode")
    case = module.LiverResectionPlanningLogic().sceneLogic.case_from_nodes(nodes["liver"], nodes["tumours"])
    assert len(case.tumours) == 1


def test_parameter_node_is_created_with_its_defaults(module, scene):
    logic = module.LiverResectionPlanningLogic()
    parameters = logic.getParameterNode()
    assert parameters.liver is None and parameters.tumours is None and parameters.vessels is None
    assert parameters.plan is None and parameters.referenceLine is None
    assert (parameters.method, parameters.surfaceType, parameters.degree) == ("sphere", "bezier", 3)
    assert parameters.liveUpdate is True and parameters.marginThresholdMm == 10.0
    assert list(parameters.tumourSegmentIds) == [] and parameters.liverSegmentId == ""
    assert scene.GetNumberOfNodesByClass("vtkMRMLScriptedModuleNode") == 1
    again = module.LiverResectionPlanningLogic().getParameterNode()  # the singleton, as on enter()
    assert again.parameterNode is parameters.parameterNode
    assert scene.GetNumberOfNodesByClass("vtkMRMLScriptedModuleNode") == 1


def test_optional_inputs_can_be_set_to_none(module, scene):
    logic = module.LiverResectionPlanningLogic()
    parameters = logic.getParameterNode()
    nodes = logic.loadPhantomCase(parameters)
    assert parameters.vessels is nodes["vessels"] and parameters.volumetryLabelmap is nodes["labelmap"]
    for field in ("vessels", "tumours", "volumetryLabelmap", "liver"):
        setattr(parameters, field, None)
        assert getattr(parameters, field) is None
    parameters.liver = nodes["liver"]
    assert parameters.liver is nodes["liver"]


def test_every_logic_method_the_panel_calls_runs(module, scene, tmp_path):
    import liverplan

    queued, schedule = queue_timer()
    logic = Recorder(module.LiverResectionPlanningLogic(schedule=schedule))
    parameters = logic.getParameterNode()
    for key, value in OPTIONS.items():
        setattr(parameters, key, value)
    logic.loadPhantomCase(parameters)
    logic.assignSegments(parameters)  # what updateGUIFromParameterNode asks
    logic.roleNodes(parameters)
    line = logic.placeReferencePoints(parameters, None)
    logic.createSurface(parameters, progress=None)
    p_internal, p_external = adapters.line_endpoints(line)
    case = logic.case(parameters)
    direct = liverplan.plan_resection(
        case, p_internal=p_internal, p_external=p_external, **logic.planParameters(parameters)
    )
    rows = adapters.table_rows(logic.planSummary(parameters)["table"])
    assert rows["Resected volume"] == pytest.approx(direct.volumes["resected_ml"], rel=1e-9)
    assert rows["Safety margin, tumour 1"] == pytest.approx(direct.margins[0].min_mm, rel=1e-9)
    logic.computeVolumes(parameters, progress=None)
    logic.setLiveUpdate(parameters, False)
    logic.setLiveUpdate(parameters, True)
    logic.updateDisplay(parameters)
    logic.setSegmentChoices(parameters, liver="", tumours=[], portal=[], hepatic=[])
    logic.savePlan(parameters, tmp_path / "plan.json")
    loaded = logic.loadPlan(parameters, tmp_path / "plan.json")
    assert adapters.table_rows(loaded.results_table)["Resected volume"] == pytest.approx(rows["Resected volume"])
    written = logic.exportReport(parameters, tmp_path / "report")
    assert (tmp_path / "report" / "plan.json").is_file() and written
    assert len(logic.restorePlans()) == 2
    # The resections table: the reference line as resection 1, then a second one; the
    # combined numbers are plan_resection's with both resections.
    parameters.resectionName, parameters.resectionTumours = "first", "1"
    logic.addResection(parameters, progress=None)
    first_plan = parameters.plan
    assert logic.resectionRows(parameters) == [("first", "sphere", "1", logic.resections.rows(first_plan)[0].colour, True)]
    step = (p_internal - p_external) * 0.1  # a sphere deeper in the liver, over the same tumour
    second_line = scene.AddNewNodeByClass("vtkMRMLMarkupsLineNode", "second")
    adapters.set_markups_points(second_line, np.array([p_internal + step, p_external + step]))
    parameters.referenceLine, parameters.resectionName = second_line, "second"
    logic.addResection(parameters, progress=None)
    assert parameters.plan is first_plan and len(logic.resectionRows(parameters)) == 2
    specs = [dict(method="sphere", p_internal=a, p_external=b, tumours=[0], name=n)
             for (a, b), n in (((p_internal, p_external), "first"), ((p_internal + step, p_external + step), "second"))]  # fmt: skip
    options = {k: v for k, v in logic.planParameters(parameters).items() if k != "method"}
    both = liverplan.plan_resection(logic.case(parameters), resections=specs, **options)
    rows = adapters.table_rows(logic.planSummary(parameters)["table"])
    assert rows["Resected volume"] == pytest.approx(both.volumes["resected_ml"], rel=1e-9)
    logic.editResection(parameters, "select", 0)
    parameters.resectionName = "renamed"
    logic.editResection(parameters, "rename", 0)
    logic.editResection(parameters, "remove", 1)
    assert [r[0] for r in logic.resectionRows(parameters)] == ["renamed"]
    logic.computeVolumes(parameters, progress=None)
    logic.updateDisplay(parameters)
    logic.savePlan(parameters, tmp_path / "table-plan.json")
    assert len(liverplan.ResectionPlan.from_json(tmp_path / "table-plan.json").resections) == 1
    missing = panel_calls() - logic.called
    assert not missing, f"Logic methods the panel calls and this test does not run: {missing}"


def test_module_self_test_passes(module, scene):
    class Parent:
        path = str(MODULE_FILE)

    module.LiverResectionPlanning(Parent()).runTest(msec=0)  # as Slicer's "Test" button does


def test_parameter_node_survives_a_scene_save_and_reload(module, scene, tmp_path):
    logic = module.LiverResectionPlanningLogic()
    parameters = logic.getParameterNode()
    nodes = logic.loadPhantomCase(parameters)
    parameters.gridSize, parameters.marginThresholdMm, parameters.surfaceType = 40, 7.5, "bspline"
    parameters.portalSegmentIds, parameters.hepaticSegmentIds = ["portal"], ["hepatic"]
    parameters.showRemnant = False
    adapters.save_scene(scene, tmp_path / "scene.mrml")
    reopened = new_scene()
    reopened.SetURL(str(tmp_path / "scene.mrml"))
    assert reopened.Connect()
    slicer.mrmlScene = reopened
    restored = module.LiverResectionPlanningLogic().getParameterNode()
    assert restored.liver.GetName() == nodes["liver"].GetName() and restored.liver.GetScene() is reopened
    assert restored.vessels.IsA("vtkMRMLSegmentationNode") and restored.volumetryLabelmap is not None
    assert (restored.gridSize, restored.marginThresholdMm, restored.surfaceType) == (40, 7.5, "bspline")
    assert list(restored.portalSegmentIds) == ["portal"] and list(restored.hepaticSegmentIds) == ["hepatic"]
    assert restored.showRemnant is False and restored.plan is None
    # The restored choices are kept: no default overwrites them.
    assert module.LiverResectionPlanningLogic().assignSegments(restored)["portal"] == ["portal"]


def test_drag_of_20_moves_previews_20_times_and_evaluates_once_after_the_last(module, scene):
    queued, schedule = queue_timer()
    logic = module.LiverResectionPlanningLogic(schedule=schedule)
    parameters = logic.getParameterNode()
    for key, value in OPTIONS.items():
        setattr(parameters, key, value)
    logic.loadPhantomCase(parameters)
    line = logic.placeReferencePoints(parameters)
    nodes = logic.createSurface(parameters)
    scene_logic = logic.sceneLogic
    progress = []
    scene_logic.progress = lambda fraction, message: progress.append(message)  # the widget's status bar
    before = adapters.table_rows(nodes.results_table)
    plan = scene_logic.plan_of(nodes)
    point = plan.surface.control_points[1, 2]
    _, p_external = adapters.line_endpoints(line)
    away = (point - p_external) / np.linalg.norm(point - p_external)
    shapes = []
    for step in range(1, 21):
        scene_logic.move_control_point(nodes, 1, 2, point + 0.6 * step * away)
        shapes.append(slicer.util.arrayFromModelPoints(nodes.resection_model).copy())
        assert scene_logic.previews == step and scene_logic.full_evaluations == 0
        assert adapters.table_rows(nodes.results_table) == before  # results wait for the end
    assert all(np.abs(a - b).max() > 1e-3 for a, b in zip(shapes, shapes[1:]))  # the preview follows
    assert len(queued) == 20
    for callback in queued[:-1]:  # timers of earlier moves were restarted: they do nothing
        callback()
    assert scene_logic.full_evaluations == 0 and progress == []  # previews report no progress
    queued[-1]()
    assert "volumetry" in progress and "vessel contacts" in progress
    assert scene_logic.full_evaluations == 1 and scene_logic.previews == 20
    after = adapters.table_rows(nodes.results_table)
    direct = plan.with_control_point(1, 2, point + 12.0 * away).reevaluate(scene_logic.case_of(nodes))
    assert after["Resected volume"] == pytest.approx(direct.volumes["resected_ml"], rel=1e-9)
    assert after["Resected volume"] > before["Resected volume"] + 1.0


# liver-case-a's files as the segments a user would hold in one segmentation.
CASE_A_SEGMENTS = {
    "liver": "liver.vtk", "tumour": "liver_tumours.vtk", "portal vein": "portal_vein.vtk",
    "hepatic veins": "hepatic_veins.vtk",
}  # fmt: skip


def case_a_reference_points(case):
    """The sphere of test_slicer_scene's liver-case-a plan: P_E 60 mm from the tumour's centre
    along the paper's direction, the sphere holding the tumour with a 10 mm margin (the
    automatic placement cuts this large, central tumour)."""
    from liverplan import geometry
    from liverplan.stages.contour import initial_reference_points

    _, p_external = initial_reference_points(case.liver, case.tumours)
    centre = geometry.centre_of_mass(case.tumours[0])
    direction = (p_external - centre) / np.linalg.norm(p_external - centre)
    p_external = centre + 60.0 * direction
    radius = np.linalg.norm(geometry.points_of(case.tumours[0]) - p_external, axis=1).max() + 10.0
    return p_external - radius * direction, p_external


@pytest.mark.data
@pytest.mark.slow
def test_liver_case_a_as_one_segmentation_plans_like_plan_resection(module, scene, case_a_dir, case_a):
    import liverplan
    from liverplan.cases.io import read_mesh
    from liverplan.kernels.geometry import enclosed_volume_mm3
    from LiverResectionPlanningLib.inputs import add_segmentation

    meshes = {name: read_mesh(case_a_dir / file) for name, file in CASE_A_SEGMENTS.items()}
    segmentation = add_segmentation(scene, meshes, name="liver-case-a")
    logic = module.LiverResectionPlanningLogic(schedule=queue_timer()[1])
    parameters = logic.getParameterNode()
    parameters.liver = segmentation  # nothing else chosen: no tumour, no vessel node, no segment
    parameters.gridSize, parameters.voxelSizeMm, parameters.efaPower = 30, 2.0, 0.99
    choices = logic.assignSegments(parameters)
    names = {s: segmentation.GetSegmentation().GetSegment(s).GetName() for ids in choices.values() for s in ids}
    assert {role: [names[s] for s in ids] for role, ids in choices.items()} == {
        "liver": ["liver"], "tumours": ["tumour"], "portal": ["portal vein"], "hepatic": ["hepatic veins"],
    }  # fmt: skip
    case = logic.case(parameters)
    assert len(case.tumours) == 1 and sorted(case.vessels) == ["hepatic", "portal"]
    assert enclosed_volume_mm3(case.tumours[0]) == pytest.approx(enclosed_volume_mm3(case_a.tumours[0]), rel=1e-3)
    p_internal, p_external = case_a_reference_points(case)
    line = scene.AddNewNodeByClass("vtkMRMLMarkupsLineNode", "Reference points")
    adapters.set_markups_points(line, np.array([p_internal, p_external]), ["P_I", "P_E"])
    parameters.referenceLine = line
    nodes = logic.createSurface(parameters)
    rows = adapters.table_rows(nodes.results_table)
    p_internal, p_external = adapters.line_endpoints(line)
    direct = liverplan.plan_resection(
        case, p_internal=p_internal, p_external=p_external, **logic.planParameters(parameters)
    )
    for quantity, key in (("Resected volume", "resected_ml"), ("Remnant volume", "remnant_ml"),
                          ("Total liver volume", "total_ml")):  # fmt: skip
        assert rows[quantity] == pytest.approx(direct.volumes[key], rel=1e-9), quantity
    assert rows["Safety margin, tumour 1"] == pytest.approx(direct.margins[0].min_mm, rel=1e-9)
    assert "Safety margin, tumour 2" not in rows  # the tumour is one tumour, no vessel became one
    crossings = sorted(v for k, v in rows.items() if k.startswith("Vessel crossing"))
    assert crossings == pytest.approx(sorted(c.calibre_mm for c in direct.vessel_contacts))
    assert all(c.vessel in ("portal", "hepatic") for c in direct.vessel_contacts)


class StandIn:
    """A Qt widget stand-in: any attribute can be set (``enabled``, ``visible``, ``text``)."""

    def setMRMLTableNode(self, node):
        self.table = node


class TableWidgetStandIn(StandIn):
    """QTableWidget stand-in: keeps the rows written into it."""

    def __init__(self):
        self.rows, self.columns, self.items, self.selected = 0, 0, {}, None

    def setColumnCount(self, count):
        self.columns = count

    def setHorizontalHeaderLabels(self, labels):
        self.header = list(labels)

    def setRowCount(self, count):
        self.rows, self.items = count, {}

    def setItem(self, row, column, item):
        self.items[row, column] = item

    def item(self, row, column):
        return self.items[row, column]

    def selectRow(self, row):
        self.selected = row


class SegmentSelectorStandIn(StandIn):
    """qMRMLSegmentSelectorWidget stand-in: like Slicer's, given a segmentation it selects
    the first segment and emits its change signal to the module's slot."""

    def __init__(self, slot):
        self.slot, self.node, self.current, self.selected = slot, None, "", []

    def currentNode(self):
        return self.node

    def setCurrentNode(self, node):
        self.node = node
        segmentation = node.GetSegmentation()
        self.current = segmentation.GetNthSegmentID(0) if segmentation.GetNumberOfSegments() else ""
        self.slot(self.current)  # currentSegmentChanged(QString)

    def setCurrentSegmentID(self, segment_id):
        self.current = segment_id

    def setSelectedSegmentIDs(self, ids):
        self.selected = list(ids)

    def currentSegmentID(self):
        return self.current

    def selectedSegmentIDs(self):
        return list(self.selected)


def test_a_saved_segment_choice_survives_the_selectors_automatic_pick(module, scene):
    """The widget's own methods with stand-in widgets (ScriptedLoadableModuleWidget's
    constructor needs the Qt application, so the widget object is made without it)."""
    from liverplan import phantom
    from LiverResectionPlanningLib.inputs import add_segmentation

    case = phantom.ellipsoid_case(resolution=48)
    meshes = {"tumour": case.tumours[0], "liver": case.liver, "portal vein": case.vessels["portal"]}
    segmentation = add_segmentation(scene, meshes)  # the tumour first: the selector's automatic pick
    ids = {segmentation.GetSegmentation().GetSegment(s).GetName(): s for s in
           (segmentation.GetSegmentation().GetNthSegmentID(i) for i in range(3))}  # fmt: skip
    widget = object.__new__(module.LiverResectionPlanningWidget)
    widget.logic = module.LiverResectionPlanningLogic(schedule=queue_timer()[1])
    widget._updatingGui = False
    selectors = {name: SegmentSelectorStandIn(widget.onSegmentsChanged) for name, _, _ in module.SEGMENT_SELECTORS}
    widget.ui = type("UI", (), {})()
    for name in ("referenceLineSelector", "placeFromViewButton", "contourCurveSelector", "controlPointsSpinBox",
                 "voxelSizeSliderWidget", "createSurfaceButton", "computeVolumesButton", "savePlanButton",
                 "exportReportButton", "loadPlanButton", "resultsTableView", "statusLabel", "addResectionButton"):  # fmt: skip
        setattr(widget.ui, name, StandIn())
    widget.ui.resectionsTable = TableWidgetStandIn()
    for name, selector in selectors.items():
        setattr(widget.ui, name, selector)
    parameters = widget.logic.getParameterNode()
    widget._parameterNode = parameters
    # A scene reopened with the user's choices: the defaults were given and then changed.
    parameters.liver = segmentation
    parameters.segmentDefaultsGivenFor = [segmentation.GetID()]
    parameters.liverSegmentId, parameters.tumourSegmentIds = ids["liver"], [ids["tumour"]]
    widget.updateGUIFromParameterNode()
    assert parameters.liverSegmentId == ids["liver"]  # not the automatic pick (the tumour)
    assert selectors["liverSegmentSelector"].currentSegmentID() == ids["liver"]
    assert selectors["tumourSegmentsSelector"].selectedSegmentIDs() == [ids["tumour"]]
    assert widget.ui.createSurfaceButton.enabled is False  # no reference points yet
    # A choice the user makes in a selector is stored.
    selectors["portalSegmentsSelector"].setSelectedSegmentIDs([ids["portal vein"]])
    widget.onSegmentsChanged([ids["portal vein"]])
    assert list(parameters.portalSegmentIds) == [ids["portal vein"]]
    assert parameters.liverSegmentId == ids["liver"]


def test_plan_display_markups_parts_and_margin_colours(module, scene):
    logic = module.LiverResectionPlanningLogic(schedule=queue_timer()[1])
    parameters = logic.getParameterNode()
    for key, value in OPTIONS.items():
        setattr(parameters, key, value)
    logic.loadPhantomCase(parameters)
    line = logic.placeReferencePoints(parameters)
    nodes = logic.createSurface(parameters)
    unconstrained = slicer.vtkMRMLMarkupsDisplayNode.SnapModeUnconstrained
    for markups in (line, nodes.control_net):  # free, fixed in number, seen through the liver
        assert markups.GetDisplayNode().GetSnapMode() == unconstrained
        assert markups.GetFixedNumberOfControlPoints() and markups.GetDisplayNode().GetOccludedVisibility()
    assert nodes.contour_model.GetDisplayNode().GetVisibility2D()  # the contour in the slice views
    net = logic.sceneLogic.plan_of(nodes).surface.control_points
    assert nodes.control_polygon.GetPolyData().GetNumberOfLines() == net.shape[0] + net.shape[1]
    segmentation = nodes.result_segmentation
    assert segmentation.GetSegmentation().ContainsRepresentation("Closed surface")  # shown in 3D
    display = segmentation.GetDisplayNode()
    assert display.GetOpacity3D() == pytest.approx(parameters.resultOpacity)
    parameters.showResected, parameters.resultOpacity = False, 0.7
    logic.updateDisplay(parameters)
    assert not display.GetSegmentVisibility("Resected") and display.GetSegmentVisibility("Remnant")
    assert display.GetOpacity3D() == pytest.approx(0.7)
    red = nodes.margin_colors.GetColorTransferFunction().GetColor(7.0)  # below the 10 mm threshold
    parameters.marginThresholdMm, parameters.marginUncertaintyMm = 5.0, 1.0
    logic.updateDisplay(parameters)  # what moving the sliders does, at once
    colours = nodes.margin_colors.GetColorTransferFunction()
    assert colours.GetColor(7.0) != pytest.approx(red) and colours.GetColor(4.0) == pytest.approx(red)
