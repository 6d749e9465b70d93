"""Liver Resection Planning: parenchyma-sparing resection surfaces, volumes and margins.

Slicer's scripted-module order: Module, sample data, parameter node, Widget, Logic, Test.
The widget only reads its inputs and calls the logic; the geometry is in ``liverplan``
and the scene handling in ``LiverResectionPlanningLib``.
"""

import sys
from typing import Annotated, Union

import numpy as np
import qt
import slicer
import vtk
from slicer import (
    vtkMRMLLabelMapVolumeNode,
    vtkMRMLMarkupsClosedCurveNode,
    vtkMRMLMarkupsLineNode,
    vtkMRMLModelNode,
    vtkMRMLSegmentationNode,
    vtkMRMLTextNode,
)
from slicer.parameterNodeWrapper import Choice, Decimals, WithinRange, parameterNodeWrapper
from slicer.ScriptedLoadableModule import (
    ScriptedLoadableModule,
    ScriptedLoadableModuleLogic,
    ScriptedLoadableModuleTest,
    ScriptedLoadableModuleWidget,
)
from slicer.util import VTKObservationMixin

import liverplan
from liverplan.errors import LiverPlanError
from LiverResectionPlanningLib.adapters import line_endpoints, table_rows
from LiverResectionPlanningLib.inputs import add_segmentation
from LiverResectionPlanningLib.observers import RestartingTimer
from LiverResectionPlanningLib.panel import (
    SEGMENT_SELECTORS,
    add_resection,
    edit_resection,
    fill_resections_table,
    load_phantom,
    plan_options,
    plan_summary,
    resection_rows,
    segment_choices,
    show_segment_selectors,
    store_segment_choices,
)  # fmt: skip
from LiverResectionPlanningLib.resection_table import ResectionTableLogic, is_multi
from LiverResectionPlanningLib.roles import default_segment_choices, role_nodes, segment_inputs
from LiverResectionPlanningLib.sampledata import register_sample_data
from LiverResectionPlanningLib.scene import PLAN_ROLE, ROLE_ATTRIBUTE, ResectionPlanningSceneLogic

DOCUMENTATION_URL = "https://github.com/liverplan/LiverResectionPlanning/blob/main/docs/user_guide.md"

#
# LiverResectionPlanning
#


class LiverResectionPlanning(ScriptedLoadableModule):
    def __init__(self, parent):
        ScriptedLoadableModule.__init__(self, parent)
        self.parent.title = "Liver Resection Planning"
        self.parent.categories = ["Planning"]
        self.parent.dependencies = []
        self.parent.contributors = ["LiverResectionPlanning developers (liverplan project)"]
        self.parent.helpText = f"""
Plan a parenchyma-sparing liver resection:
<ol>
<li>Choose the liver: a model, or a segmentation holding the liver, tumour(s) and vessels (the
segments are given their roles by name or terminology; change them in the segment lists).
Or press <b>Load phantom case</b> to try the module on a synthetic liver.</li>
<li>Sphere method: orient the 3D view towards the tumour and press <b>Place reference points
from view</b>, then drag the internal point P_I (seen through the liver) and the external point
P_E. Curve method: draw a closed curve on the liver surface.</li>
<li>Press <b>Create surface</b>: the resection contour is smoothed (elliptic Fourier analysis),
filled, and a Bezier (or B-spline / NURBS) surface is fitted to it.</li>
<li>Drag the control-net points (the orange grid) to shape the surface: the surface and its
margin colours follow the drag; volumes, margins and vessel contacts are computed once the
drag ends (Live update) or on <b>Compute volumes</b>. The surface is red where it is closer to
a tumour than the margin threshold, yellow in the uncertainty band above it.</li>
<li>Save the plan or export a report (plan.json, meshes, masks, report.html).</li>
</ol>
Volumes are in ml, distances in mm. The remnant should be at least 20-30 % of the total liver
volume in a healthy liver, more after chemotherapy, steatosis or cirrhosis.
<p>Documentation: <a href="{DOCUMENTATION_URL}">{DOCUMENTATION_URL}</a></p>
"""
        self.parent.acknowledgementText = """
The method is that of d'Albenzio et al., "Optimizing Surgical Plans for Parenchyma-Sparing Liver
Resections through Contour-Guided Resection and Surface Approximation" (the method paper behind
the Slicer-Liver extension): spherical contour extraction, 3D elliptic Fourier smoothing, contour
filling and least-squares Bezier surface approximation.
"""
        icon = self.resourcePath("Icons/LiverResectionPlanning.png")
        slicer.app.connect("startupCompleted()", lambda: register_sample_data(icon))


# Sample data: the generated phantom, through Sample Data's customDownloader (LiverResectionPlanningLib.sampledata).


#
# LiverResectionPlanningParameterNode
#


@parameterNodeWrapper
class LiverResectionPlanningParameterNode:
    """Inputs and options of the module (saved with the scene).

    liver, tumours, vessels: models or segmentations. With a liver segmentation, tumours and
    vessels default to its segments. liverSegmentId, tumourSegmentIds, portalSegmentIds,
    hepaticSegmentIds: the segment of each role (defaults by name or terminology, given once
    per segmentation: segmentDefaultsGivenFor lists those, so saved choices are kept).
    method: "sphere" (reference points in referenceLine: P_I then P_E) or "curve"
    (contourCurve). voxelSizeMm is used when no volumetryLabelmap is given.
    plan: the plan node (a text node holding the plan JSON) shown in the panel.
    resectionName, resectionTumours: name and tumours (from 1, "1,3") of the next resection.
    """

    liver: Union[vtkMRMLModelNode, vtkMRMLSegmentationNode, None]  # noqa: UP007  (the wrapper needs the None)
    liverSegmentId: str
    tumours: Union[vtkMRMLModelNode, vtkMRMLSegmentationNode, None]  # noqa: UP007
    tumourSegmentIds: list[str]
    vessels: Union[vtkMRMLModelNode, vtkMRMLSegmentationNode, None]  # noqa: UP007
    portalSegmentIds: list[str]
    hepaticSegmentIds: list[str]
    segmentDefaultsGivenFor: list[str]
    method: Annotated[str, Choice(["sphere", "curve"])] = "sphere"
    referenceLine: vtkMRMLMarkupsLineNode
    contourCurve: vtkMRMLMarkupsClosedCurveNode
    contourPoints: Annotated[int, WithinRange(16, 1000)] = 100
    efaPower: Annotated[float, WithinRange(0.9, 1.0), Decimals(5)] = 0.9999
    surfaceType: Annotated[str, Choice(["bezier", "bspline", "nurbs"])] = "bezier"
    degree: Annotated[int, WithinRange(1, 5)] = 3
    controlPointsPerDirection: Annotated[int, WithinRange(4, 12)] = 6
    gridSize: Annotated[int, WithinRange(10, 200)] = 50
    liveUpdate: bool = True
    volumetryLabelmap: vtkMRMLLabelMapVolumeNode
    voxelSizeMm: Annotated[float, WithinRange(0.3, 3.0)] = 1.0
    marginThresholdMm: Annotated[float, WithinRange(0.0, 30.0)] = 10.0
    marginUncertaintyMm: Annotated[float, WithinRange(0.0, 10.0)] = 5.0
    showResected: bool = True
    showRemnant: bool = True
    resultOpacity: Annotated[float, WithinRange(0.0, 1.0)] = 0.4
    plan: vtkMRMLTextNode
    resectionName: str
    resectionTumours: str


#
# LiverResectionPlanningWidget
#

class LiverResectionPlanningWidget(ScriptedLoadableModuleWidget, VTKObservationMixin):
    def __init__(self, parent=None):
        ScriptedLoadableModuleWidget.__init__(self, parent)
        VTKObservationMixin.__init__(self)
        self.logic = None
        self._parameterNode = None
        self._parameterNodeGuiTag = None
        self._updatingGui = False

    def setup(self):
        ScriptedLoadableModuleWidget.setup(self)
        uiWidget = slicer.util.loadUI(self.resourcePath("UI/LiverResectionPlanning.ui"))
        self.layout.addWidget(uiWidget)
        self.ui = slicer.util.childWidgetVariables(uiWidget)
        uiWidget.setMRMLScene(slicer.mrmlScene)
        self.logic = LiverResectionPlanningLogic()
        self.logic.sceneLogic.on_error = self.showEditError
        self.logic.sceneLogic.progress = _statusProgress  # the evaluation after a drag
        self.ui.planSelector.addAttribute("vtkMRMLTextNode", ROLE_ATTRIBUTE, PLAN_ROLE)

        self.addObserver(slicer.mrmlScene, slicer.mrmlScene.StartCloseEvent, self.onSceneStartClose)
        self.addObserver(slicer.mrmlScene, slicer.mrmlScene.EndCloseEvent, self.onSceneEndClose)
        self.addObserver(slicer.mrmlScene, slicer.mrmlScene.EndImportEvent, self.onSceneImported)

        self.ui.loadPhantomButton.connect("clicked(bool)", self.onLoadPhantom)
        self.ui.placeFromViewButton.connect("clicked(bool)", self.onPlaceFromView)
        self.ui.createSurfaceButton.connect("clicked(bool)", self.onCreateSurface)
        self.ui.computeVolumesButton.connect("clicked(bool)", self.onComputeVolumes)
        self.ui.savePlanButton.connect("clicked(bool)", self.onSavePlan)
        self.ui.loadPlanButton.connect("clicked(bool)", self.onLoadPlan)
        self.ui.exportReportButton.connect("clicked(bool)", self.onExportReport)
        self.ui.liveUpdateCheckBox.connect("toggled(bool)", self.onLiveUpdateToggled)
        self.ui.addResectionButton.connect("clicked(bool)", self.onAddResection)
        self.ui.removeResectionButton.connect("clicked(bool)", lambda: self.onEditResection("remove"))
        self.ui.renameResectionButton.connect("clicked(bool)", lambda: self.onEditResection("rename"))
        self.ui.resectionsTable.connect("cellClicked(int,int)", lambda row, column: self.onEditResection("select"))
        # Segment choices are not parameter-node types the GUI connector handles: bound here.
        self.ui.liverSegmentSelector.connect("currentSegmentChanged(QString)", self.onSegmentsChanged)
        for name, _, _ in SEGMENT_SELECTORS[1:]:
            getattr(self.ui, name).connect("segmentSelectionChanged(QStringList)", self.onSegmentsChanged)

        self.initializeParameterNode()

    def cleanup(self):
        self.removeObservers()
        if self.logic is not None:
            self.logic.sceneLogic.stop_observing()

    def enter(self):
        self.initializeParameterNode()

    def exit(self):
        if self._parameterNode:
            self._parameterNode.disconnectGui(self._parameterNodeGuiTag)
            self._parameterNodeGuiTag = None
            self.removeObserver(
                self._parameterNode, vtk.vtkCommand.ModifiedEvent, self.updateGUIFromParameterNode
            )

    def onSceneStartClose(self, caller, event):
        self.setParameterNode(None)

    def onSceneEndClose(self, caller, event):
        if self.parent.isEntered:
            self.initializeParameterNode()

    def onSceneImported(self, caller, event):
        with slicer.util.tryWithErrorDisplay("Could not restore the resection plans of the scene."):
            self.logic.restorePlans()

    def onReload(self):
        """Reload liverplan and the library before the module, so their edits take effect."""
        for name in [n for n in sys.modules if n.split(".")[0] in ("liverplan", "LiverResectionPlanningLib")]:
            del sys.modules[name]
        ScriptedLoadableModuleWidget.onReload(self)

    def initializeParameterNode(self):
        self.setParameterNode(self.logic.getParameterNode())

    def setParameterNode(self, inputParameterNode):
        if self._parameterNode:
            self._parameterNode.disconnectGui(self._parameterNodeGuiTag)
            self.removeObserver(
                self._parameterNode, vtk.vtkCommand.ModifiedEvent, self.updateGUIFromParameterNode
            )
        self._parameterNode = inputParameterNode
        if self._parameterNode:
            self._parameterNodeGuiTag = self._parameterNode.connectGui(self.ui)
            self.addObserver(
                self._parameterNode, vtk.vtkCommand.ModifiedEvent, self.updateGUIFromParameterNode
            )
            self.updateGUIFromParameterNode()

    def updateGUIFromParameterNode(self, caller=None, event=None):
        """Show what depends on the choices: segment selectors, enabled buttons, results."""
        parameters = self._parameterNode
        if parameters is None or self._updatingGui:
            return
        self._updatingGui = True  # the selectors' own signals must not overwrite saved choices
        try:
            self.logic.assignSegments(parameters)
            nodes = self.logic.roleNodes(parameters)
            show_segment_selectors(self.ui, nodes, parameters)
            sphere = parameters.method == "sphere"
            self.ui.referenceLineSelector.enabled = sphere
            self.ui.placeFromViewButton.enabled = sphere and parameters.liver is not None
            self.ui.contourCurveSelector.enabled = not sphere
            self.ui.controlPointsSpinBox.enabled = parameters.surfaceType != "bezier"
            self.ui.voxelSizeSliderWidget.enabled = parameters.volumetryLabelmap is None
            ready = parameters.liver is not None and nodes["tumours"] is not None
            reference = parameters.referenceLine if sphere else parameters.contourCurve
            self.ui.createSurfaceButton.enabled = bool(ready and reference is not None)
            hasPlan = parameters.plan is not None
            for button in (self.ui.computeVolumesButton, self.ui.savePlanButton, self.ui.exportReportButton):
                button.enabled = hasPlan
            self.ui.loadPlanButton.enabled = ready
            self.ui.addResectionButton.enabled = bool(ready and reference is not None)
            with slicer.util.tryWithErrorDisplay("Could not update the display of the plan."):
                self.logic.updateDisplay(parameters)
            self.showResults()
        finally:
            self._updatingGui = False

    def showResults(self):
        summary = self.logic.planSummary(self._parameterNode)
        self.ui.resultsTableView.setMRMLTableNode(summary["table"])
        self.ui.statusLabel.text = summary["status"]
        fill_resections_table(self.ui.resectionsTable, self.logic.resectionRows(self._parameterNode))

    def showEditError(self, message):
        self.ui.statusLabel.text = "Not evaluated: " + message

    def onSegmentsChanged(self, *args):
        """A segment choice made in a selector (not the selector's own pick while the GUI is
        being updated from the parameter node)."""
        if self._parameterNode is None or self._updatingGui:
            return
        with slicer.util.tryWithErrorDisplay("Could not change the segment choice."):
            self.logic.setSegmentChoices(
                self._parameterNode,
                liver=self.ui.liverSegmentSelector.currentSegmentID(),
                tumours=list(self.ui.tumourSegmentsSelector.selectedSegmentIDs()),
                portal=list(self.ui.portalSegmentsSelector.selectedSegmentIDs()),
                hepatic=list(self.ui.hepaticSegmentsSelector.selectedSegmentIDs()),
            )

    def threeDViewCamera(self):
        viewNode = slicer.app.layoutManager().threeDWidget(0).mrmlViewNode()
        return slicer.modules.cameras.logic().GetViewActiveCameraNode(viewNode)

    def onLoadPhantom(self):
        with slicer.util.tryWithErrorDisplay("Could not create the phantom case.", waitCursor=True):
            self.logic.loadPhantomCase(self._parameterNode)

    def onPlaceFromView(self):
        with slicer.util.tryWithErrorDisplay("Could not place the reference points.", waitCursor=True):
            self.logic.placeReferencePoints(self._parameterNode, self.threeDViewCamera())

    def onCreateSurface(self):
        with slicer.util.tryWithErrorDisplay("Could not create the resection surface.", waitCursor=True):
            self.logic.createSurface(self._parameterNode, progress=_statusProgress)

    def onComputeVolumes(self):
        with slicer.util.tryWithErrorDisplay("Could not compute the volumes.", waitCursor=True):
            self.logic.computeVolumes(self._parameterNode, progress=_statusProgress)
            self.showResults()

    def onLiveUpdateToggled(self, enabled):
        with slicer.util.tryWithErrorDisplay("Could not change live update."):
            self.logic.setLiveUpdate(self._parameterNode, enabled)

    def onAddResection(self):
        with slicer.util.tryWithErrorDisplay("Could not add the resection.", waitCursor=True):
            self.logic.addResection(self._parameterNode, progress=_statusProgress)

    def onEditResection(self, action):
        with slicer.util.tryWithErrorDisplay(f"Could not {action} the resection.", waitCursor=True):
            self.logic.editResection(self._parameterNode, action, self.ui.resectionsTable.currentRow())
            self.showResults()

    def onSavePlan(self):
        path = qt.QFileDialog.getSaveFileName(self.parent, "Save resection plan", "", "Plan files (*.json)")
        if path:
            with slicer.util.tryWithErrorDisplay("Could not save the plan.", waitCursor=True):
                self.logic.savePlan(self._parameterNode, path)

    def onLoadPlan(self):
        path = qt.QFileDialog.getOpenFileName(self.parent, "Load resection plan", "", "Plan files (*.json)")
        if path:
            with slicer.util.tryWithErrorDisplay("Could not load the plan.", waitCursor=True):
                self.logic.loadPlan(self._parameterNode, path)

    def onExportReport(self):
        folder = qt.QFileDialog.getExistingDirectory(self.parent, "Export the plan's report to a folder")
        if folder:
            with slicer.util.tryWithErrorDisplay("Could not export the report.", waitCursor=True):
                written = self.logic.exportReport(self._parameterNode, folder)
                slicer.util.infoDisplay(f"Wrote {len(written)} files to {folder}.")


def _statusProgress(fraction, message):
    slicer.util.showStatusMessage(f"Planning: {message} ({fraction:.0%})")
    slicer.app.processEvents()


#
# LiverResectionPlanningLogic
#


class LiverResectionPlanningLogic(ScriptedLoadableModuleLogic):
    """The parameter node turned into calls of ``self.sceneLogic`` (the scripting API, see
    docs/user_guide.md); ``schedule(delay_ms, callback)`` runs the evaluation after a drag."""

    def __init__(self, scene=None, schedule=None):
        ScriptedLoadableModuleLogic.__init__(self)
        schedule = schedule or RestartingTimer()
        self.sceneLogic = ResectionPlanningSceneLogic(scene or slicer.mrmlScene, schedule=schedule, resectograms=True)
        self.resections = ResectionTableLogic(self.sceneLogic)  # several resections: add, remove, rename, select

    def getParameterNode(self):
        return LiverResectionPlanningParameterNode(super().getParameterNode())

    def roleNodes(self, parameters):
        """The node of each role (liver, tumours, portal, hepatic)."""
        return role_nodes(parameters.liver, parameters.tumours, parameters.vessels)

    def setSegmentChoices(self, parameters, *, liver=None, tumours=None, portal=None, hepatic=None):
        """Store the segments chosen for each role (None keeps a role's choice)."""
        store_segment_choices(parameters, {"liver": liver, "tumours": tumours, "portal": portal,
                                                 "hepatic": hepatic})  # fmt: skip

    def assignSegments(self, parameters):
        """Give default segment roles (name / terminology) for segmentations not seen before;
        returns the choices (saved choices are kept)."""
        current = segment_choices(parameters)
        choices, done = default_segment_choices(
            parameters.liver, parameters.tumours, parameters.vessels, current, parameters.segmentDefaultsGivenFor
        )
        if choices != current or done != list(parameters.segmentDefaultsGivenFor):
            store_segment_choices(parameters, choices, done=done)
        return choices

    def inputs(self, parameters):
        """Input nodes and segment choices of a plan (see ResectionPlanningSceneLogic.create_plan)."""
        choices = self.assignSegments(parameters)
        return segment_inputs(parameters.liver, parameters.tumours, parameters.vessels, choices)

    @staticmethod
    def planParameters(parameters):
        """Keyword options of liverplan.plan_resection from the panel."""
        return plan_options(parameters)

    def loadPhantomCase(self, parameters):
        """Add the synthetic liver (ellipsoid, one tumour, two vessels) and select it."""
        return load_phantom(self.sceneLogic, parameters)

    def case(self, parameters):
        inputs = self.inputs(parameters)
        return self.sceneLogic.case_from_nodes(
            inputs.pop("liver"), inputs.pop("tumours"), inputs.pop("vessels"),
            labelmap=parameters.volumetryLabelmap, **inputs,
        )  # fmt: skip

    def placeReferencePoints(self, parameters, cameraNode=None):
        line = self.sceneLogic.place_reference_points(
            self.case(parameters), parameters.referenceLine, camera_node=cameraNode
        )
        with slicer.util.NodeModify(parameters):
            parameters.referenceLine = line
            parameters.method = "sphere"
        return line

    def createSurface(self, parameters, progress=None):
        """Plan from the panel's inputs; the new plan is the one live plan."""
        planNodes = self.sceneLogic.create_plan(
            self.inputs(parameters),
            reference_line=parameters.referenceLine,
            closed_curve=parameters.contourCurve,
            labelmap=parameters.volumetryLabelmap,
            margin_uncertainty_mm=parameters.marginUncertaintyMm,
            progress=progress,
            **self.planParameters(parameters),
        )
        self.sceneLogic.set_live_update(planNodes, parameters.liveUpdate)
        parameters.plan = planNodes.plan_node
        self.updateDisplay(parameters)
        return planNodes

    def _planNodes(self, parameters):
        if parameters.plan is None:
            raise ValueError("Create a surface or choose a plan first.")
        return self.sceneLogic.nodes_of(parameters.plan)

    def _planLogic(self, parameters):
        """The logic of the current plan: its resections table, or the scene logic."""
        return self.resections if is_multi(parameters.plan) else self.sceneLogic

    def addResection(self, parameters, progress=None):
        """One more resection in the plan's resections table (a plan without one gets a new one)."""
        node = add_resection(self.resections, parameters, self.inputs(parameters), progress=progress)
        self.updateDisplay(parameters)
        return node

    def editResection(self, parameters, action, index):
        """"remove", "rename" (to parameters.resectionName) or "select" resection ``index``."""
        edit_resection(self.resections, parameters, action, index)

    def resectionRows(self, parameters):
        return resection_rows(self.resections, None if parameters is None else parameters.plan)

    def computeVolumes(self, parameters, progress=None):
        plan = self._planLogic(parameters).reevaluate(self._planNodes(parameters), progress=progress)
        self.updateDisplay(parameters)
        return plan

    def setLiveUpdate(self, parameters, enabled):
        if parameters.plan is not None:
            self._planLogic(parameters).set_live_update(parameters.plan, enabled)

    def updateDisplay(self, parameters):
        """Margin colours, resected part and remnant of the current plan as the panel says."""
        if parameters is None or parameters.plan is None:
            return
        planNodes = self.sceneLogic.nodes_of(parameters.plan)
        self._planLogic(parameters).recolour(
            planNodes, threshold_mm=parameters.marginThresholdMm, uncertainty_mm=parameters.marginUncertaintyMm
        )
        self.sceneLogic.show_parts(
            planNodes, resected=parameters.showResected, remnant=parameters.showRemnant,
            opacity=parameters.resultOpacity,
        )  # fmt: skip

    def savePlan(self, parameters, path):
        self._planLogic(parameters).save_plan(self._planNodes(parameters), path)

    def loadPlan(self, parameters, path):
        planNodes = self.sceneLogic.load_plan(
            path,
            self.inputs(parameters),
            reference_line=parameters.referenceLine,
            closed_curve=parameters.contourCurve,
            labelmap=parameters.volumetryLabelmap,
            margin_uncertainty_mm=parameters.marginUncertaintyMm,
        )
        parameters.plan = planNodes.plan_node
        return planNodes

    def exportReport(self, parameters, folder):
        return self._planLogic(parameters).export_report(self._planNodes(parameters), folder)

    def restorePlans(self):
        """The plans of a loaded scene, their edits observed again (resections tables included)."""
        plans = self.sceneLogic.plans_in_scene()
        self.resections.restore(plans)
        return plans

    def planSummary(self, parameters):
        """The results table node and a status line (warnings) of the selected plan."""
        plan = None if parameters is None else parameters.plan
        return plan_summary(self.resections if is_multi(plan) else self.sceneLogic, plan)


#
# LiverResectionPlanningTest
#


class LiverResectionPlanningTest(ScriptedLoadableModuleTest):
    """Self-test: the parameter node and the Logic driven as the panel drives them."""

    def setUp(self):
        slicer.mrmlScene.Clear()

    def runTest(self):
        self.setUp()
        self.test_panel_plan_drag_and_display()
        self.setUp()
        self.test_one_segmentation_gives_each_segment_one_role()

    def test_panel_plan_drag_and_display(self):
        self.delayDisplay("Planning on the phantom from the parameter node")
        queued = []  # the debounce timer, run by hand
        logic = LiverResectionPlanningLogic(schedule=lambda delayMs, callback: queued.append(callback))
        parameters = logic.getParameterNode()
        self.assertIsNone(parameters.liver)
        self.assertEqual((parameters.method, parameters.liveUpdate), ("sphere", True))
        logic.loadPhantomCase(parameters)
        parameters.gridSize = 30
        line = logic.placeReferencePoints(parameters)
        planNodes = logic.createSurface(parameters)
        rows, (internal, external) = table_rows(planNodes.results_table), line_endpoints(line)
        direct = liverplan.plan_resection(logic.case(parameters), p_internal=internal, p_external=external,
                                          **logic.planParameters(parameters))  # fmt: skip
        for quantity, key in (("Resected volume", "resected_ml"), ("Remnant volume", "remnant_ml")):
            self.assertAlmostEqual(rows[quantity], direct.volumes[key], places=6)
        self.assertAlmostEqual(rows["Resected volume"] + rows["Remnant volume"], rows["Total liver volume"], places=6)
        self.assertEqual(rows["Cuts tumour 1"], 0.0)
        self.assertEqual(logic.planSummary(parameters)["status"][:10], "Evaluated.")

        self.delayDisplay("Dragging a control-net point: previews, then one evaluation")
        point = logic.sceneLogic.plan_of(planNodes).surface.control_points[1, 1]
        away = (point - external) / np.linalg.norm(point - external)
        for step in range(1, 6):
            logic.sceneLogic.move_control_point(planNodes, 1, 1, point + 2.0 * step * away)
        self.assertEqual((logic.sceneLogic.previews, logic.sceneLogic.full_evaluations), (5, 0))
        for callback in queued:
            callback()
        self.assertEqual(logic.sceneLogic.full_evaluations, 1)
        self.assertGreater(table_rows(planNodes.results_table)["Resected volume"], rows["Resected volume"] + 1.0)

        self.delayDisplay("Display options and a second plan")
        parameters.showRemnant = False
        logic.updateDisplay(parameters)
        segmentsDisplay = planNodes.result_segmentation.GetDisplayNode()
        self.assertEqual([segmentsDisplay.GetSegmentVisibility(s) for s in ("Resected", "Remnant")], [True, False])
        parameters.vessels = None  # optional input
        second = logic.createSurface(parameters)
        self.assertNotIn("Vessel crossing", " ".join(table_rows(second.results_table)))
        live = [n.GetAttribute("LiverResectionPlanning.LiveUpdate") for n in (planNodes.plan_node, second.plan_node)]
        self.assertEqual(live, ["0", "1"])  # one plan is live at a time
        self.delayDisplay("Test passed: the panel's plan, drag and display agree with liverplan")

    def test_one_segmentation_gives_each_segment_one_role(self):
        self.delayDisplay("Liver, tumour and vessels as segments of one segmentation")
        case = liverplan.cases.phantom.ellipsoid_case(resolution=64)
        meshes = {"liver": case.liver, "tumour": case.tumours[0], "portal vein": case.vessels["portal"],
                  "hepatic veins": case.vessels["hepatic"]}  # fmt: skip
        segmentation = add_segmentation(slicer.mrmlScene, meshes, name="Liver case")
        logic = LiverResectionPlanningLogic()
        parameters = logic.getParameterNode()
        parameters.liver = segmentation
        choices = logic.assignSegments(parameters)
        self.assertEqual({role: len(ids) for role, ids in choices.items()},
                         {"liver": 1, "tumours": 1, "portal": 1, "hepatic": 1})  # fmt: skip
        planCase = logic.case(parameters)
        self.assertEqual((len(planCase.tumours), sorted(planCase.vessels)), (1, ["hepatic", "portal"]))
        parameters.tumourSegmentIds = choices["portal"]  # the portal vein as a tumour too
        with self.assertRaises(LiverPlanError):
            logic.case(parameters)
        self.delayDisplay("Test passed: one role per segment")
