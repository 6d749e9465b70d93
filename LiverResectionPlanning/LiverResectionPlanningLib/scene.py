"""Resection plans in an MRML scene: compute them from scene nodes, show and edit them.

:class:`ResectionPlanningSceneLogic` turns input nodes (liver, tumours and vessels as
models or segments, the reference-point line or the drawn closed curve) into a
:class:`liverplan.Case`, runs :func:`liverplan.plan_resection`, and keeps one set of
output nodes per plan up to date:

- the resection surface model, coloured by ``DistanceToTumour_mm`` with a colour table
  that is red below the margin threshold, yellow in the uncertainty band above it
  (threshold to threshold + uncertainty) and green beyond;
- the contour model (closed polyline) and the control-net markups with their polygon;
- a table of volumes and margins, and "Resected" / "Remnant" segments.

A plan lives on the scene as a text node holding the plan JSON (docs/plan-format.md),
with node references to its inputs and outputs, so saving and reopening the scene keeps
it (:meth:`plans_in_scene`). Edits of the control net (or of the reference points) are
observed: every move shows a preview at once (the surface mesh and its margin colours,
:class:`LiverResectionPlanningLib.preview.DragPreviews`), and the full evaluation (volumes,
exact margins, vessel contacts) runs once, ``debounce_ms`` after the *last* move: each move
asks ``schedule(delay_ms, callback)`` again and only the callback of the last move
evaluates (the module passes a restartable Qt timer; without one, it runs at once).
One plan is live at a time (:meth:`set_live_update`).
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable

import numpy as np
import slicer

from liverplan import Case, LiverPlanError, ResectionPlan, plan_resection
from liverplan.errors import InputError
from liverplan.outputs.folders import contour_polydata

from . import adapters, display, preview, resectogram_view
from . import inputs as input_nodes
from .display import PlanNodes
from .observers import weak_callback

__all__ = ["PlanNodes", "ResectionPlanningSceneLogic", "ROLE_ATTRIBUTE", "PLAN_ROLE"]

log = logging.getLogger(__name__)

ROLE_ATTRIBUTE = "LiverResectionPlanning.Role"
PLAN_ROLE = "Plan"
_PREFIX = "LiverResectionPlanning."
_MOVE_TOLERANCE_MM = 1e-3


class ResectionPlanningSceneLogic:
    """Plans in an MRML scene.

    Parameters
    ----------
    scene : vtkMRMLScene
    schedule : callable(delay_ms, callback), optional
        Runs ``callback`` later; used to debounce re-evaluations while the user drags
        points. None runs it at once (scripts, tests).
    debounce_ms : int
    on_error : callable(str), optional
        Told the message of a re-evaluation that failed in an observer (where no caller
        can catch it); the plan is then marked as not evaluated.
    resectograms : bool
        Update the resectogram (an image in the resectogram slice view) and the
        smallest-margin line of every evaluated plan
        (:func:`LiverResectionPlanningLib.resectogram_view.show_plan_resectograms`).
    """

    def __init__(
        self, scene, *, schedule: Callable | None = None, debounce_ms: int = 300, on_error=None,
        resectograms: bool = False,
    ) -> None:  # fmt: skip
        self.scene = scene
        self.resectograms = bool(resectograms)
        adapters.ensure_scene_support(scene)
        self._schedule = schedule or (lambda delay_ms, callback: callback())
        self.debounce_ms = int(debounce_ms)
        self.on_error = on_error
        self._plans: dict[str, ResectionPlan] = {}  # plan node ID -> plan with in-memory results
        self._cases: dict[str, tuple] = {}  # plan node ID -> (input key, Case)
        self._observations: dict[str, list] = {}
        self._pending: dict[str, Callable] = {}
        self._generation: dict[str, int] = {}  # plan node ID -> number of the last edit
        self._previews = preview.DragPreviews()
        self._updating = False
        self._evaluating = False
        self.evaluations = 0  # re-evaluations run by observers
        self.full_evaluations = 0  # of which volumes, margins and contacts
        self.previews = 0  # previews shown while dragging
        #: progress(fraction, message) of the evaluations observers run (the module shows it).
        self.progress = None
        # Node IDs are reused after the scene is closed: forget every plan then.
        self._close_tag = scene.AddObserver(
            slicer.vtkMRMLScene.EndCloseEvent, weak_callback(self, "_forget")
        )

    # ----------------------------------------------------------------- inputs
    def add_case(self, case: Case, *, name: str | None = None) -> dict:
        """Show a liverplan case in the scene (see :func:`LiverResectionPlanningLib.inputs.add_case`)."""
        return input_nodes.add_case(self.scene, case, name=name)

    def case_from_nodes(self, liver, tumours=(), vessels=(), **options) -> Case:
        """A :class:`liverplan.Case` (LPS) from scene nodes (see
        :func:`LiverResectionPlanningLib.inputs.case_from_nodes`)."""
        return input_nodes.case_from_nodes(liver, tumours, vessels, **options)

    def place_reference_points(
        self, case: Case, line_node=None, *, camera_node=None, view_up=None, view_direction=None
    ):
        """Place P_I and P_E from the 3D view's camera (METHOD.md 1a) in a line node.

        ``camera_node`` (a vtkMRMLCameraNode) gives the view; otherwise ``view_up`` and
        ``view_direction`` (LPS), else an anterior view.
        """
        from liverplan.stages.contour import initial_reference_points

        if camera_node is not None:
            view_up, view_direction = adapters.camera_view_lps(camera_node)
        p_internal, p_external = initial_reference_points(
            case.liver,
            case.tumours,
            view_up=(0, 0, 1) if view_up is None else view_up,
            view_direction=(0, 1, 0) if view_direction is None else view_direction,
        )
        if line_node is None:
            line_node = self.scene.AddNewNodeByClass("vtkMRMLMarkupsLineNode", "Reference points")
            line_node.CreateDefaultDisplayNodes()
        adapters.set_markups_points(line_node, np.array([p_internal, p_external]), ["P_I", "P_E"])
        display.style_markups(line_node, colour=(0.9, 0.2, 0.9))
        return line_node

    # ------------------------------------------------------------------ plans
    def create_plan(
        self,
        inputs: dict,
        *,
        reference_line=None,
        closed_curve=None,
        labelmap=None,
        margin_uncertainty_mm: float = 5.0,
        name: str = "Resection",
        progress=None,
        **parameters,
    ) -> PlanNodes:
        """Plan from scene nodes and show the result.

        Parameters
        ----------
        inputs : dict
            ``liver``, ``tumours``, ``vessels`` nodes and optionally ``liver_segment_id``,
            ``tumour_segment_ids``, ``vessel_segment_ids`` (see :meth:`case_from_nodes`).
        reference_line : vtkMRMLMarkupsLineNode
            P_I then P_E, for ``method="sphere"``.
        closed_curve : vtkMRMLMarkupsClosedCurveNode
            The curve drawn on the liver, for ``method="curve"``.
        labelmap : vtkMRMLLabelMapVolumeNode, optional
            Volumetry reference (default ``inputs["labelmap"]``); without one the liver
            mesh is voxelised at ``spacing_mm``.
        **parameters
            Keyword options of :func:`liverplan.plan_resection` (surface, degree, grid,
            power, contour_points, spacing_mm, margin_threshold_mm, ...).
        """
        method = parameters.get("method", "sphere")
        if method == "sphere" and reference_line is None:
            raise InputError("choose or place the reference points (a line: P_I first, then P_E)")
        if method == "curve" and closed_curve is None:
            raise InputError("choose the closed curve drawn on the liver")
        plan_node = self.scene.AddNewNodeByClass("vtkMRMLTextNode", self.scene.GenerateUniqueName(name))
        plan_node.SetAttribute(ROLE_ATTRIBUTE, PLAN_ROLE)
        self._store_inputs(plan_node, inputs, reference_line, closed_curve, labelmap)
        plan_node.SetAttribute(_PREFIX + "MarginUncertaintyMm", repr(float(margin_uncertainty_mm)))
        try:
            plan = self._plan_from_scene(plan_node, parameters, progress=progress)
        except Exception:
            self.scene.RemoveNode(plan_node)  # no half-made plan left behind
            raise
        return self.show_plan(plan, plan_node)

    def _plan_from_scene(self, plan_node, parameters: dict, *, progress=None) -> ResectionPlan:
        case = self.case_of(plan_node)
        if parameters.get("method", "sphere") == "sphere":
            p_internal, p_external = adapters.line_endpoints(plan_node.GetNodeReference("referenceLine"))
            return plan_resection(
                case, p_internal=p_internal, p_external=p_external, progress=progress, **parameters
            )
        curve = adapters.points_from_markups(plan_node.GetNodeReference("contourCurve"))
        return plan_resection(case, control_points=curve, progress=progress, **parameters)

    def _store_inputs(self, plan_node, inputs, reference_line, closed_curve, labelmap) -> None:
        if inputs.get("liver") is None:
            raise InputError("choose the liver (a model or a segmentation) first")
        if labelmap is None:
            labelmap = inputs.get("labelmap")
        plan_node.SetNodeReferenceID("liver", inputs["liver"].GetID())
        for role in ("tumours", "vessels"):
            for node in input_nodes.as_list(inputs.get(role, ())):
                plan_node.AddNodeReferenceID(role, node.GetID())
        for role, node in (
            ("referenceLine", reference_line),
            ("contourCurve", closed_curve),
            ("labelmap", labelmap),
        ):
            if node is not None:
                plan_node.SetNodeReferenceID(role, node.GetID())
        keys = ("liver_segment_id", "tumour_segment_ids", "vessel_segment_ids", "vessel_roles")
        segments = {key: inputs.get(key) for key in keys}
        plan_node.SetAttribute(_PREFIX + "Segments", json.dumps(segments))

    def case_of(self, plan_nodes) -> Case:
        """The case of a plan, rebuilt from its input nodes when they have changed."""
        plan_node = _plan_node(plan_nodes)
        liver = plan_node.GetNodeReference("liver")
        if liver is None:
            raise InputError(f"the plan '{plan_node.GetName()}' lost its liver node: load the liver again")
        tumours = _references(plan_node, "tumours")
        vessels = _references(plan_node, "vessels")
        labelmap = plan_node.GetNodeReference("labelmap")
        nodes = [liver, *tumours, *vessels] + ([labelmap] if labelmap is not None else [])
        key = tuple((n.GetID(), n.GetMTime(), _data_mtime(n)) for n in nodes)
        cached = self._cases.get(plan_node.GetID())
        if cached is not None and cached[0] == key:
            return cached[1]
        segments = json.loads(plan_node.GetAttribute(_PREFIX + "Segments") or "{}")
        case = self.case_from_nodes(
            liver, tumours, vessels, labelmap=labelmap, name=liver.GetName(), **segments
        )
        self._cases[plan_node.GetID()] = (key, case)
        return case

    def plan_of(self, plan_nodes) -> ResectionPlan:
        """The plan stored on a plan node (with in-memory results when computed here)."""
        plan_node = _plan_node(plan_nodes)
        plan = self._plans.get(plan_node.GetID())
        if plan is None:
            text = plan_node.GetText()
            if not text:
                raise InputError(f"the plan node '{plan_node.GetName()}' holds no plan")
            plan = ResectionPlan.from_json_string(text, source=plan_node.GetName())
            self._plans[plan_node.GetID()] = plan
        return plan

    def show_plan(self, plan: ResectionPlan, plan_node=None) -> PlanNodes:
        """Store a plan on its plan node and update (or create) every output node."""
        if plan_node is None:
            plan_node = self.scene.AddNewNodeByClass(
                "vtkMRMLTextNode", self.scene.GenerateUniqueName("Resection")
            )
            plan_node.SetAttribute(ROLE_ATTRIBUTE, PLAN_ROLE)
        self._plans[plan_node.GetID()] = plan
        nodes = display.output_nodes(self.scene, plan_node)
        self._updating = True
        try:
            plan_node.SetText(plan.to_json_string())
            plan_node.SetAttribute(_PREFIX + "Warnings", json.dumps(self.warnings_of(plan_node, plan)))
            mesh = plan.surface_mesh
            if mesh is None:  # an edited, not yet evaluated surface: show its shape
                mesh = plan.surface.mesh(plan.parameters.mesh_resolution)
            else:
                mesh = self._in_liver(plan_node, mesh)
            uncertainty = float(plan_node.GetAttribute(_PREFIX + "MarginUncertaintyMm") or 0.0)
            display.show_margin_map(nodes, mesh, plan.parameters.margin_threshold_mm, uncertainty)
            adapters.set_model_polydata(nodes.contour_model, contour_polydata(plan.contour_points))
            display.show_control_net(nodes, plan.surface.control_points)
            plan_node.SetAttribute(
                _PREFIX + "NetShape", "{},{}".format(*plan.surface.control_points.shape[:2])
            )
            display.show_results(nodes, plan)
            if self.resectograms and plan.evaluated:
                resectogram_view.show_plan_resectograms(self.scene, plan_node, plan, self.case_of(plan_node))
        finally:
            self._updating = False
        self._prepare_preview(plan_node, plan, uncertainty)
        self._observe(nodes)
        return nodes

    def _prepare_preview(self, plan_node, plan: ResectionPlan, uncertainty_mm: float) -> None:
        """Build the drag preview now, with the plan, not at the first move of a drag."""
        try:
            self._previews.prepare(plan_node.GetID(), plan, self.case_of(plan_node), uncertainty_mm=uncertainty_mm)
        except LiverPlanError as exc:  # a drag shows the surface without colours and says why
            log.info("no drag preview of %s: %s", plan_node.GetName(), exc)

    def warnings_of(self, plan_nodes, plan: ResectionPlan | None = None) -> list[str]:
        """The plan's warnings after those of its case (input repairs, a tumour partly
        outside the liver: :func:`liverplan.cases.case.checked_case`)."""
        plan_node = _plan_node(plan_nodes)
        try:
            case_warnings = list(self.case_of(plan_node).warnings)
        except LiverPlanError as exc:  # inputs removed or changed into something refused
            case_warnings = [str(exc)]
        plan_warnings = list((plan or self.plan_of(plan_node)).warnings)
        return list(dict.fromkeys(case_warnings + plan_warnings))

    def _in_liver(self, plan_node, mesh):
        """The surface clipped to the liver, for display (its skirt reaches far outside)."""
        try:
            spacing = self.plan_of(plan_node).parameters.spacing_mm
            return display.clipped_to_liver(mesh, self.case_of(plan_node), spacing_mm=spacing)
        except LiverPlanError as exc:  # no liver to clip to: show the whole surface
            log.info("showing the unclipped surface of %s: %s", plan_node.GetName(), exc)
            return mesh

    def recolour(self, plan_nodes, *, threshold_mm: float, uncertainty_mm: float) -> None:
        """Recolour the plan's surface for another margin threshold and uncertainty band
        (at once: the distances are already on the mesh). The reported margins keep the
        plan's threshold until it is planned or evaluated again."""
        nodes = self.nodes_of(plan_nodes)
        nodes.plan_node.SetAttribute(_PREFIX + "MarginUncertaintyMm", repr(float(uncertainty_mm)))
        top = display.margin_color_table(nodes.margin_colors, threshold_mm, uncertainty_mm)
        model_display = nodes.resection_model.GetDisplayNode()
        if model_display is not None and model_display.GetScalarVisibility():
            model_display.SetScalarRange(-1.0, top)
        self._prepare_preview(nodes.plan_node, self.plan_of(nodes), float(uncertainty_mm))

    def show_parts(self, plan_nodes, *, resected: bool = True, remnant: bool = True, opacity: float = 0.4) -> None:
        """Show or hide the resected part and the remnant (see :func:`display.show_result_parts`)."""
        display.show_result_parts(self.nodes_of(plan_nodes), resected=resected, remnant=remnant, opacity=opacity)

    # ------------------------------------------------------------------ edits
    def move_control_point(self, plan_nodes, i: int, j: int, position_lps) -> None:
        """Move control point (i, j) of the net (LPS, mm), as a drag in the 3D view would."""
        nodes = self.nodes_of(plan_nodes)
        net = adapters.control_net_from_markups(nodes.control_net, _net_shape(nodes.plan_node))
        net[i, j] = np.asarray(position_lps, dtype=np.float64)
        adapters.set_control_net(nodes.control_net, net)

    def reevaluate(self, plan_nodes, *, progress=None) -> ResectionPlan:
        """Re-evaluate a plan with its control net as it is now in the scene: surface mesh,
        volumes and margins (METHOD.md 4: the surface is re-evaluated, never re-fitted)."""
        nodes = self.nodes_of(plan_nodes)
        plan = self._edited_plan(nodes).reevaluate(self.case_of(nodes), progress=progress)
        self.show_plan(plan, nodes.plan_node)
        return plan

    def replan(self, plan_nodes, *, progress=None) -> ResectionPlan:
        """Plan again from the current reference points / curve with the same parameters."""
        nodes = self.nodes_of(plan_nodes)
        parameters = self.plan_of(nodes).parameters.to_dict()
        plan = self._plan_from_scene(nodes.plan_node, parameters, progress=progress)
        self.show_plan(plan, nodes.plan_node)
        return plan

    def _edited_plan(self, nodes: PlanNodes) -> ResectionPlan:
        plan = self.plan_of(nodes)
        net = adapters.control_net_from_markups(nodes.control_net, plan.surface.control_points.shape[:2])
        # Markups keep positions to about 1e-6 mm: smaller differences are not edits.
        moved = np.argwhere(np.any(np.abs(net - plan.surface.control_points) > _MOVE_TOLERANCE_MM, axis=-1))
        for i, j in moved:
            plan = plan.with_control_point(int(i), int(j), net[i, j])
        return plan

    def set_live_update(self, plan_nodes, enabled: bool) -> None:
        """Re-evaluate automatically (debounced) after every edit, or only show the edited
        surface and mark the results as out of date until :meth:`reevaluate`.

        One plan is live at a time: making one live makes every other plan not live.
        """
        nodes = self.nodes_of(plan_nodes)
        if enabled:
            for other in self._plan_nodes_in_scene():
                if other is not nodes.plan_node:
                    other.SetAttribute(_PREFIX + "LiveUpdate", "0")
        nodes.plan_node.SetAttribute(_PREFIX + "LiveUpdate", "1" if enabled else "0")

    def _plan_nodes_in_scene(self) -> list:
        nodes = self.scene.GetNodesByClass("vtkMRMLTextNode")
        found = [nodes.GetItemAsObject(index) for index in range(nodes.GetNumberOfItems())]
        return [node for node in found if node.GetAttribute(ROLE_ATTRIBUTE) == PLAN_ROLE]

    def _observe(self, nodes: PlanNodes) -> None:
        plan_id = nodes.plan_node.GetID()
        if plan_id in self._observations:
            return
        event = slicer.vtkMRMLMarkupsNode.PointModifiedEvent
        watched = [(nodes.control_net, weak_callback(self, "_on_net_edited", plan_id))]
        for role in ("referenceLine", "contourCurve"):
            node = nodes.plan_node.GetNodeReference(role)
            if node is not None:
                watched.append((node, weak_callback(self, "_on_reference_edited", plan_id)))
        self._observations[plan_id] = [
            (node, node.AddObserver(event, callback)) for node, callback in watched
        ]

    def stop_observing(self) -> None:
        """Remove every observer this logic added (call before dropping the logic)."""
        self._forget()
        self.scene.RemoveObserver(self._close_tag)

    def _forget(self) -> None:
        for observations in self._observations.values():
            for node, tag in observations:
                node.RemoveObserver(tag)
        self._observations.clear()
        self._plans.clear()
        self._cases.clear()
        self._pending.clear()
        self._generation.clear()
        self._previews.forget()

    def _live(self, plan_id: str) -> bool:
        node = self.scene.GetNodeByID(plan_id)
        return node is not None and node.GetAttribute(_PREFIX + "LiveUpdate") != "0"

    def _on_net_edited(self, plan_id: str) -> None:
        if self._updating:
            return
        self._show_preview(plan_id)
        self._debounce(plan_id, lambda: self._run_edit(plan_id, full=self._live(plan_id)))

    def _show_preview(self, plan_id: str, *, replanned: bool = False) -> None:
        """The dragged surface and its margin colours, at once (no volumes, no contacts);
        ``replanned``: the surface fitted to the moved reference points (no evaluation)."""
        if self.scene.GetNodeByID(plan_id) is None:
            return
        nodes = self.nodes_of(plan_id)
        self._updating = True
        try:
            if replanned:
                parameters = {**self.plan_of(nodes).parameters.to_dict(), "evaluate": False}
                plan = self._plan_from_scene(nodes.plan_node, parameters)
            else:
                plan = self._edited_plan(nodes)
            threshold = plan.parameters.margin_threshold_mm
            uncertainty = float(nodes.plan_node.GetAttribute(_PREFIX + "MarginUncertaintyMm") or 0.0)
            mesh = self._previews.show(plan_id, plan, self.case_of(nodes), uncertainty_mm=uncertainty)
            display.show_margin_map(nodes, mesh, threshold, uncertainty)
            adapters.set_model_polydata(nodes.control_polygon, display.control_polygon(plan.surface.control_points))
            self.previews += 1
        except LiverPlanError as exc:  # the full evaluation after the drag reports it
            log.info("no preview of %s: %s", nodes.plan_node.GetName(), exc)
        finally:
            self._updating = False

    def _on_reference_edited(self, plan_id: str) -> None:
        if not self._updating and self._live(plan_id):
            self._show_preview(plan_id, replanned=True)
            self._debounce(plan_id, lambda: self._run_edit(plan_id, replan=True))

    def _debounce(self, plan_id: str, callback: Callable) -> None:
        self._pending[plan_id] = callback  # the last edit wins
        generation = self._generation.get(plan_id, 0) + 1
        self._generation[plan_id] = generation
        self._schedule(self.debounce_ms, lambda: self._fire(plan_id, generation))

    def _fire(self, plan_id: str, generation: int) -> None:
        if self._generation.get(plan_id) != generation:  # a later move restarted the wait
            return
        if self._evaluating:  # the progress display let a timer through: wait for the running one
            self._schedule(self.debounce_ms, lambda: self._fire(plan_id, generation))
            return
        callback = self._pending.pop(plan_id, None)
        if callback is not None:
            self._evaluating = True
            try:
                callback()
            finally:
                self._evaluating = False

    def _run_edit(self, plan_id: str, *, full: bool = False, replan: bool = False) -> None:
        if self.scene.GetNodeByID(plan_id) is None:  # removed while the timer ran
            return
        nodes = self.nodes_of(plan_id)
        try:
            if replan:
                self.replan(nodes, progress=self.progress)
            elif full:
                self.reevaluate(nodes, progress=self.progress)
            else:
                self.show_plan(self._edited_plan(nodes), nodes.plan_node)
            self.evaluations += 1
            self.full_evaluations += int(replan or full)
        except LiverPlanError as exc:
            log.warning("re-evaluation of %s failed: %s", nodes.plan_node.GetName(), exc)
            nodes.plan_node.SetAttribute(_PREFIX + "LastError", str(exc))
            adapters.fill_table(nodes.results_table, [("Evaluated", 0.0, "no: " + str(exc))])
            if self.on_error is not None:
                self.on_error(str(exc))
            return
        nodes.plan_node.RemoveAttribute(_PREFIX + "LastError")

    # ------------------------------------------------------------- scene, files
    def nodes_of(self, plan_nodes) -> PlanNodes:
        """The PlanNodes of a plan node (or its ID), creating missing outputs."""
        if isinstance(plan_nodes, PlanNodes):
            return plan_nodes
        node = self.scene.GetNodeByID(plan_nodes) if isinstance(plan_nodes, str) else plan_nodes
        if node is None or node.GetAttribute(ROLE_ATTRIBUTE) != PLAN_ROLE:
            raise InputError("choose a resection plan (a plan node made by this module)")
        return display.output_nodes(self.scene, node)

    def plans_in_scene(self) -> list[PlanNodes]:
        """Every plan stored in the scene (e.g. after loading a saved scene): its results
        table is rewritten from the plan and its edits are observed again."""
        found = []
        for node in self._plan_nodes_in_scene():
            plan_nodes = self.nodes_of(node)
            # The table file keeps 6 digits; the plan JSON keeps them all.
            display.show_results(plan_nodes, self.plan_of(plan_nodes))
            self._observe(plan_nodes)
            found.append(plan_nodes)
        return found

    def save_plan(self, plan_nodes, path) -> None:
        """Write the plan (with the control net as edited in the scene) to a plan file."""
        nodes = self.nodes_of(plan_nodes)
        self._edited_plan(nodes).to_json(path)

    def load_plan(
        self,
        path,
        inputs: dict,
        *,
        reference_line=None,
        closed_curve=None,
        labelmap=None,
        margin_uncertainty_mm: float = 5.0,
        evaluate: bool = True,
    ) -> PlanNodes:
        """Load a plan file for the given input nodes and show it (re-evaluated on them)."""
        plan = ResectionPlan.from_json(path)
        plan_node = self.scene.AddNewNodeByClass(
            "vtkMRMLTextNode", self.scene.GenerateUniqueName(plan.case_name)
        )
        plan_node.SetAttribute(ROLE_ATTRIBUTE, PLAN_ROLE)
        plan_node.SetAttribute(_PREFIX + "MarginUncertaintyMm", repr(float(margin_uncertainty_mm)))
        self._store_inputs(plan_node, inputs, reference_line, closed_curve, labelmap)
        if evaluate:
            plan = plan.reevaluate(self.case_of(plan_node))
        return self.show_plan(plan, plan_node)

    def export_report(self, plan_nodes, folder, *, render: bool = False) -> dict:
        """Write the plan's output folder (plan.json, meshes, masks, report.html)."""
        from liverplan.outputs.folders import prepare_output_folder, write_plan_outputs

        nodes = self.nodes_of(plan_nodes)
        plan = self.plan_of(nodes)
        case = self.case_of(nodes)
        if not plan.evaluated or plan.volumetry is None:
            plan = self.reevaluate(nodes)
        return write_plan_outputs(plan, case, prepare_output_folder(folder, force=True), render=render)

    def save_scene(self, path) -> None:
        """Save the scene as an .mrml file with every node's data written beside it."""
        adapters.save_scene(self.scene, path)


def _references(node, role: str) -> list:
    return [node.GetNthNodeReference(role, i) for i in range(node.GetNumberOfNodeReferences(role))]


def _data_mtime(node) -> int:
    for getter in ("GetPolyData", "GetImageData", "GetSegmentation"):
        data = getattr(node, getter, lambda: None)()
        if data is not None:
            return data.GetMTime()
    return 0


def _plan_node(plan_nodes):
    return plan_nodes.plan_node if isinstance(plan_nodes, PlanNodes) else plan_nodes


def _net_shape(plan_node) -> tuple[int, int]:
    shape = plan_node.GetAttribute(_PREFIX + "NetShape") or "4,4"
    rows, cols = (int(v) for v in shape.split(","))
    return rows, cols
