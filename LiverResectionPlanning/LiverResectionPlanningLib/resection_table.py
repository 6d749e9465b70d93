"""Plans with several resections in an MRML scene: the panel's resections table.

A multi-resection plan is a plan node (a text node with the plan JSON, role "Plan",
attribute ``LiverResectionPlanning.Multi``) whose ordered node references ``resection``
name one text node per resection (role "Resection"). Each resection node holds its name,
colour, method and tumours, and references its own nodes: the reference line (P_I, P_E)
or the closed curve, the surface model, the contour, the control net and its polygon.
The plan node keeps the combined outputs (results table, "Resected" / "Remnant"
segments) of :func:`LiverResectionPlanningLib.display.output_nodes`.

Every change (add, remove, a moved control point or reference point) re-evaluates the one
plan of all resections together (:meth:`liverplan.ResectionPlan.reevaluate`): the volumes
are combined, a voxel removed twice counts once. The *selected* resection is the live one:
its control net can be dragged (the others are locked) and its surface shows the margin
colours; the others show their own colour. Drags are debounced like single plans (the
scene logic's ``schedule``): the control polygon follows at once, the evaluation runs once
after the last move.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass, replace

import numpy as np
import slicer

from liverplan import LiverPlanError, ResectionPlan, plan_resection
from liverplan.errors import InputError
from liverplan.outputs.folders import contour_polydata
from liverplan.planning.planfile import input_identity

from . import adapters, display, resectogram_view
from .observers import weak_callback
from .scene import _PREFIX, PLAN_ROLE, ROLE_ATTRIBUTE

__all__ = ["RESECTION_ROLE", "RESECTION_COLOURS", "ResectionRow", "ResectionTableLogic", "is_multi"]

log = logging.getLogger(__name__)

RESECTION_ROLE = "Resection"
#: Colours of resections 1, 2, ... (RGB 0-1), repeated after the last.
RESECTION_COLOURS = (
    (0.2, 0.8, 0.3), (0.3, 0.5, 0.95), (0.95, 0.55, 0.1), (0.8, 0.3, 0.85), (0.1, 0.8, 0.8), (0.9, 0.85, 0.2),
)  # fmt: skip
#: Node references of a resection node -> (MRML class, name suffix) of its own outputs.
_OWN_OUTPUTS = {
    "surface": ("vtkMRMLModelNode", "surface"),
    "contour": ("vtkMRMLModelNode", "contour"),
    "controlNet": ("vtkMRMLMarkupsFiducialNode", "control net"),
    "controlPolygon": ("vtkMRMLModelNode", "control polygon"),
}
#: The single-surface outputs of the plan node, unused (hidden) by a multi-resection plan.
_UNUSED = ("resectionModel", "contourModel", "controlNet", "controlPolygon")
_MOVE_TOLERANCE_MM = 1e-3


@dataclass(frozen=True)
class ResectionRow:
    """One row of the resections table."""

    index: int
    name: str
    colour: tuple
    method: str
    tumours: tuple
    selected: bool
    node: object


class ResectionTableLogic:
    """Add, remove, rename and select the resections of plans in a scene.

    Parameters
    ----------
    scene_logic : ResectionPlanningSceneLogic
        Gives the scene, the case of a plan node (its input nodes, checked) and the
        debounce ``schedule`` of drags.
    """

    def __init__(self, scene_logic) -> None:
        self.scene_logic = scene_logic
        self.scene = scene_logic.scene
        self._plans: dict[str, ResectionPlan] = {}  # plan node ID -> evaluated plan
        self._observations: dict[str, list] = {}  # resection node ID -> [(node, tag)]
        self.evaluations = 0
        self._updating = False

    # --------------------------------------------------------------- creation
    def create(self, inputs: dict, *, labelmap=None, name: str = "Plan", margin_uncertainty_mm: float = 5.0, **parameters):
        """An empty multi-resection plan node for the given inputs (see
        :meth:`ResectionPlanningSceneLogic.create_plan`); ``parameters`` are the common
        options of :func:`liverplan.plan_resection` (grid, surface, spacing_mm, ...)."""
        unknown = {"method", "p_internal", "p_external", "control_points", "tumours", "resections"} & set(parameters)
        if unknown:
            raise InputError(f"per-resection options {sorted(unknown)} belong to add_resection")
        plan_node = self.scene.AddNewNodeByClass("vtkMRMLTextNode", self.scene.GenerateUniqueName(name))
        plan_node.SetAttribute(ROLE_ATTRIBUTE, PLAN_ROLE)
        plan_node.SetAttribute(_PREFIX + "Multi", "1")
        plan_node.SetAttribute(_PREFIX + "MarginUncertaintyMm", repr(float(margin_uncertainty_mm)))
        plan_node.SetAttribute(_PREFIX + "Parameters", json.dumps(parameters))
        try:
            self.scene_logic._store_inputs(plan_node, inputs, None, None, labelmap)
            self.scene_logic.case_of(plan_node)  # refuse unusable inputs now
        except Exception:
            self.scene.RemoveNode(plan_node)
            raise
        nodes = display.output_nodes(self.scene, plan_node)
        for role in _UNUSED:
            _hide(plan_node.GetNodeReference(role))
        return nodes

    def add_resection(
        self, plan_nodes, *, reference_line=None, closed_curve=None, tumours=None, name: str = "", progress=None,
        evaluate: bool = True,
    ):  # fmt: skip
        """Plan one more resection (sphere from a reference line, or a drawn closed curve)
        for ``tumours`` (0-based; a sphere without them takes the tumours inside it),
        re-evaluate all together and select the new one. Returns its resection node."""
        plan_node = _plan_node(plan_nodes)
        if (reference_line is None) == (closed_curve is None):
            raise InputError("give the new resection either reference points (a line: P_I, P_E) or a closed curve")
        case = self.scene_logic.case_of(plan_node)
        spec = self._spec(reference_line, closed_curve, tumours, name or f"resection {self.count(plan_node) + 1}")
        planned = plan_resection(case, resections=[spec], evaluate=False, progress=progress, **self._common(plan_node))
        resection = planned.resections[0]
        index = self.count(plan_node)
        node = self.scene.AddNewNodeByClass("vtkMRMLTextNode", f"{plan_node.GetName()} {resection.name}")
        node.SetAttribute(ROLE_ATTRIBUTE, RESECTION_ROLE)
        node.SetAttribute(_PREFIX + "Colour", json.dumps(RESECTION_COLOURS[index % len(RESECTION_COLOURS)]))
        node.SetAttribute(_PREFIX + "ResectionName", resection.name)
        for role, marker in (("referenceLine", reference_line), ("contourCurve", closed_curve)):
            if marker is not None:
                node.SetNodeReferenceID(role, marker.GetID())
        plan_node.AddNodeReferenceID("resection", node.GetID())
        resections = [*self._edited_resections(plan_node), resection]
        self._plans[plan_node.GetID()] = ResectionPlan.from_resections(case.name, resections, inputs=input_identity(case))
        self.select(plan_node, index)
        if evaluate:
            self.reevaluate(plan_node, progress=progress)
        else:
            self._show(plan_node)
        return node

    def remove_resection(self, plan_nodes, index: int, *, progress=None) -> None:
        """Remove resection ``index`` (0-based) and its nodes; re-evaluate the others."""
        plan_node = _plan_node(plan_nodes)
        nodes = self.resection_nodes(plan_node)
        if not 0 <= index < len(nodes):
            raise InputError(f"the plan has {len(nodes)} resection(s): no resection {index + 1}")
        resections = self._edited_resections(plan_node)
        del resections[index]
        self._stop_observing(nodes[index])
        for role in _OWN_OUTPUTS:
            own = nodes[index].GetNodeReference(role)
            if own is not None:
                self.scene.RemoveNode(own)
        plan_node.RemoveNthNodeReferenceID("resection", index)
        self.scene.RemoveNode(nodes[index])
        if not resections:  # nothing left to evaluate
            self._plans.pop(plan_node.GetID(), None)
            plan_node.SetText("")
            adapters.fill_table(display.output_nodes(self.scene, plan_node).results_table, [("Evaluated", 0.0, "no resection")])
            return
        self._plans[plan_node.GetID()] = ResectionPlan.from_resections(
            self._plans[plan_node.GetID()].case_name, resections, inputs=self._plans[plan_node.GetID()].inputs
        )
        selected = self.selected(plan_node)
        self.select(plan_node, min(selected - (selected > index), len(resections) - 1))
        self.reevaluate(plan_node, progress=progress)

    def rename_resection(self, plan_nodes, index: int, name: str) -> None:
        """Give resection ``index`` a new name (in the plan, the table and its node names)."""
        plan_node = _plan_node(plan_nodes)
        name = str(name).strip()
        if not name:
            raise InputError("a resection needs a name")
        node = self.resection_nodes(plan_node)[index]
        node.SetAttribute(_PREFIX + "ResectionName", name)
        node.SetName(f"{plan_node.GetName()} {name}")
        for role, (_, suffix) in _OWN_OUTPUTS.items():
            own = node.GetNodeReference(role)
            if own is not None:
                own.SetName(f"{plan_node.GetName()} {name} {suffix}")
        plan = self._plans.get(plan_node.GetID())
        if plan is not None:
            resections = list(plan.resections)
            resections[index] = replace(resections[index], name=name)
            renamed = ResectionPlan.from_resections(plan.case_name, resections, inputs=plan.inputs)
            # The results stay valid: a name changes no number.
            fields = ("volumes", "volumetry", "margins", "vessel_contacts", "evaluation_warnings", "timings",
                      "resection_results", "findings", "tumour_resections")  # fmt: skip
            renamed = replace(renamed, **{f: getattr(plan, f) for f in fields})
            if renamed.resection_results:
                results = [dict(r) for r in renamed.resection_results]
                results[index]["name"] = name
                renamed = replace(renamed, resection_results=tuple(results))
            self._plans[plan_node.GetID()] = renamed
            plan_node.SetText(renamed.to_json_string())
            display.show_results(display.output_nodes(self.scene, plan_node), renamed)

    def select(self, plan_nodes, index: int) -> None:
        """Make resection ``index`` the live one: its net draggable and observed, its
        surface in margin colours; the other nets locked, their surfaces in their colour."""
        plan_node = _plan_node(plan_nodes)
        nodes = self.resection_nodes(plan_node)
        if not 0 <= index < len(nodes):
            raise InputError(f"the plan has {len(nodes)} resection(s): no resection {index + 1}")
        plan_node.SetAttribute(_PREFIX + "SelectedResection", str(int(index)))
        if index < plan_node.GetNumberOfNodeReferences("resectogram"):
            resectogram_view.show_in_slice_view(self.scene, plan_node.GetNthNodeReference("resectogram", index))
        for number, node in enumerate(nodes):
            outputs = self._outputs(node)
            outputs["controlNet"].SetLocked(number != index)
            surface_display = outputs["surface"].GetDisplayNode()
            has_margins = outputs["surface"].GetPolyData() is not None and (
                outputs["surface"].GetPolyData().GetPointData().GetArray(display.MARGIN_ARRAY) is not None
            )
            surface_display.SetScalarVisibility(number == index and has_margins)
            surface_display.SetOpacity(1.0 if number == index else 0.6)
            self._observe(plan_node, node, live=number == index)

    def restore(self, plans) -> None:
        """Observe again the resections of the plans of a loaded scene (the PlanNodes of
        ``scene_logic.plans_in_scene()``): the selected resection of each plan with a
        resections table is live again, as it was when the scene was saved."""
        for plan_nodes in plans:
            plan_node = _plan_node(plan_nodes)
            if is_multi(plan_node) and self.count(plan_node):
                self.select(plan_node, min(self.selected(plan_node), self.count(plan_node) - 1))

    # ------------------------------------------------------------------ state
    def resection_nodes(self, plan_nodes) -> list:
        plan_node = _plan_node(plan_nodes)
        return [plan_node.GetNthNodeReference("resection", i) for i in range(plan_node.GetNumberOfNodeReferences("resection"))]

    def count(self, plan_nodes) -> int:
        return _plan_node(plan_nodes).GetNumberOfNodeReferences("resection")

    def selected(self, plan_nodes) -> int:
        return int(_plan_node(plan_nodes).GetAttribute(_PREFIX + "SelectedResection") or 0)

    def rows(self, plan_nodes) -> list[ResectionRow]:
        """The resections table: one row per resection, in order."""
        plan_node = _plan_node(plan_nodes)
        plan = self.plan_of(plan_node)
        selected = self.selected(plan_node)
        return [
            ResectionRow(
                index=i, name=node.GetAttribute(_PREFIX + "ResectionName") or f"resection {i + 1}",
                colour=tuple(json.loads(node.GetAttribute(_PREFIX + "Colour") or "[1, 1, 1]")),
                method=r.method, tumours=tuple(r.tumours or ()), selected=i == selected, node=node,
            )  # fmt: skip
            for i, (node, r) in enumerate(zip(self.resection_nodes(plan_node), plan.resections if plan else ()))
        ]

    def plan_of(self, plan_nodes) -> ResectionPlan | None:
        """The plan of all resections (None before the first is added)."""
        plan_node = _plan_node(plan_nodes)
        plan = self._plans.get(plan_node.GetID())
        if plan is None and plan_node.GetText():
            plan = ResectionPlan.from_json_string(plan_node.GetText(), source=plan_node.GetName())
            self._plans[plan_node.GetID()] = plan
        return plan

    def nodes_of(self, plan_nodes):
        """The PlanNodes of a multi-resection plan node (its combined outputs)."""
        plan_node = _plan_node(plan_nodes)
        if not is_multi(plan_node):
            raise InputError("choose a plan with a resections table (made with Add resection)")
        return display.output_nodes(self.scene, plan_node)

    def recolour(self, plan_nodes, *, threshold_mm: float, uncertainty_mm: float) -> None:
        """Recolour every resection's surface for another margin threshold and band (the
        margins reported keep the plan's threshold until it is evaluated again)."""
        nodes = self.nodes_of(plan_nodes)
        nodes.plan_node.SetAttribute(_PREFIX + "MarginUncertaintyMm", repr(float(uncertainty_mm)))
        top = display.margin_color_table(nodes.margin_colors, threshold_mm, uncertainty_mm)
        for node in self.resection_nodes(nodes.plan_node):
            surface = node.GetNodeReference("surface")
            if surface is not None and surface.GetDisplayNode() is not None:
                surface.GetDisplayNode().SetScalarRange(-1.0, top)

    def set_live_update(self, plan_nodes, enabled: bool) -> None:
        """Evaluate after every drag of the selected resection (debounced), or only move
        its control polygon until :meth:`reevaluate`."""
        _plan_node(plan_nodes).SetAttribute(_PREFIX + "LiveUpdate", "1" if enabled else "0")

    def save_plan(self, plan_nodes, path) -> None:
        """Write the plan file of all resections, with the control nets as edited."""
        plan = self.plan_of(plan_nodes)
        if plan is None:
            raise InputError("add a resection first")
        plan_node = _plan_node(plan_nodes)
        ResectionPlan.from_resections(plan.case_name, self._edited_resections(plan_node), inputs=plan.inputs).to_json(path)

    def export_report(self, plan_nodes, folder, *, render: bool = False) -> dict:
        """Write the plan's output folder (plan.json, meshes, masks, report.html)."""
        from liverplan.outputs.folders import prepare_output_folder, write_plan_outputs

        plan = self.reevaluate(plan_nodes)
        case = self.scene_logic.case_of(_plan_node(plan_nodes))
        return write_plan_outputs(plan, case, prepare_output_folder(folder, force=True), render=render)

    # ------------------------------------------------------------ evaluation
    def move_control_point(self, plan_nodes, index: int, i: int, j: int, position_lps) -> None:
        """Move control point (i, j) of resection ``index`` (LPS mm), as a drag would."""
        net_node = self._outputs(self.resection_nodes(plan_nodes)[index])["controlNet"]
        net = adapters.control_net_from_markups(net_node, self.plan_of(plan_nodes).resections[index].surface.control_points.shape[:2])
        net[i, j] = np.asarray(position_lps, dtype=np.float64)
        adapters.set_control_net(net_node, net)

    def reevaluate(self, plan_nodes, *, progress=None) -> ResectionPlan:
        """Evaluate every resection together with the control nets as they are in the scene."""
        plan_node = _plan_node(plan_nodes)
        plan = self.plan_of(plan_node)
        if plan is None:
            raise InputError("add a resection first")
        edited = ResectionPlan.from_resections(plan.case_name, self._edited_resections(plan_node), inputs=plan.inputs)
        plan = edited.reevaluate(self.scene_logic.case_of(plan_node), progress=progress)
        self._plans[plan_node.GetID()] = plan
        self.evaluations += 1
        self._show(plan_node)
        return plan

    def replan_resection(self, plan_nodes, index: int, *, progress=None) -> ResectionPlan:
        """Plan resection ``index`` again from its reference points or curve (the others kept)."""
        plan_node = _plan_node(plan_nodes)
        node = self.resection_nodes(plan_node)[index]
        old = self.plan_of(plan_node).resections[index]
        spec = self._spec(node.GetNodeReference("referenceLine"), node.GetNodeReference("contourCurve"), old.tumours, old.name)
        case = self.scene_logic.case_of(plan_node)
        fresh = plan_resection(case, resections=[spec], evaluate=False, **self._common(plan_node)).resections[0]
        resections = self._edited_resections(plan_node)
        resections[index] = fresh
        plan = self.plan_of(plan_node)
        self._plans[plan_node.GetID()] = ResectionPlan.from_resections(plan.case_name, resections, inputs=plan.inputs)
        return self.reevaluate(plan_node, progress=progress)

    def _edited_resections(self, plan_node) -> list:
        """The plan's resections with the control points moved in the scene."""
        plan = self.plan_of(plan_node)
        if plan is None:
            return []
        resections = list(plan.resections)
        for index, (node, resection) in enumerate(zip(self.resection_nodes(plan_node), resections)):
            net_node = node.GetNodeReference("controlNet")
            shape = resection.surface.control_points.shape[:2]
            if net_node is None or net_node.GetNumberOfControlPoints() != shape[0] * shape[1]:
                continue  # not shown yet
            net = adapters.control_net_from_markups(net_node, shape)
            # Markups keep positions to about 1e-6 mm: smaller differences are not edits.
            for i, j in np.argwhere(np.any(np.abs(net - resection.surface.control_points) > _MOVE_TOLERANCE_MM, axis=-1)):
                resection = resection.with_control_point(int(i), int(j), net[i, j])
            resections[index] = resection
        return resections

    def _spec(self, reference_line, closed_curve, tumours, name) -> dict:
        spec = {"name": name, "tumours": None if tumours is None else list(tumours)}
        if closed_curve is not None:
            return {**spec, "method": "curve", "control_points": adapters.points_from_markups(closed_curve)}
        p_internal, p_external = adapters.line_endpoints(reference_line)
        return {**spec, "method": "sphere", "p_internal": p_internal, "p_external": p_external}

    @staticmethod
    def _common(plan_node) -> dict:
        common = json.loads(plan_node.GetAttribute(_PREFIX + "Parameters") or "{}")
        return {k: tuple(v) if isinstance(v, list) else v for k, v in common.items()}

    # --------------------------------------------------------------- display
    def _outputs(self, node) -> dict:
        """The own output nodes of a resection node, created (in its colour) when missing."""
        colour = tuple(json.loads(node.GetAttribute(_PREFIX + "Colour") or "[1, 1, 1]"))
        found = {}
        for role, (class_name, suffix) in _OWN_OUTPUTS.items():
            own = node.GetNodeReference(role)
            if own is None:
                own = self.scene.AddNewNodeByClass(class_name, f"{node.GetName()} {suffix}")
                own.CreateDefaultDisplayNodes()
                display._style({"surface": "resectionModel", "contour": "contourModel"}.get(role, role), own.GetDisplayNode())
                own.GetDisplayNode().SetColor(*colour)
                if role == "controlNet":
                    own.GetDisplayNode().SetSelectedColor(*colour)
                node.SetNodeReferenceID(role, own.GetID())
            found[role] = own
        return found

    def _show(self, plan_node) -> None:
        """Write the plan JSON, the combined results and every resection's own nodes."""
        plan = self.plan_of(plan_node)
        nodes = display.output_nodes(self.scene, plan_node)
        uncertainty = float(plan_node.GetAttribute(_PREFIX + "MarginUncertaintyMm") or 0.0)
        case = self.scene_logic.case_of(plan_node)
        self._updating = True
        try:
            plan_node.SetText(plan.to_json_string())
            plan_node.SetAttribute(_PREFIX + "Warnings", json.dumps(self.warnings_of(plan_node)))
            for node, resection in zip(self.resection_nodes(plan_node), plan.resections):
                outputs = self._outputs(node)
                own = replace(
                    nodes, resection_model=outputs["surface"], contour_model=outputs["contour"],
                    control_net=outputs["controlNet"], control_polygon=outputs["controlPolygon"],
                )  # fmt: skip
                mesh = resection.surface_mesh
                if mesh is None:
                    mesh = resection.surface.mesh(resection.parameters.mesh_resolution)
                else:
                    mesh = display.clipped_to_liver(mesh, case, spacing_mm=plan.parameters.spacing_mm)
                display.show_margin_map(own, mesh, plan.parameters.margin_threshold_mm, uncertainty)
                adapters.set_model_polydata(own.contour_model, contour_polydata(resection.contour_points))
                display.show_control_net(own, resection.surface.control_points)
            display.show_results(nodes, plan)
            if self.scene_logic.resectograms and plan.evaluated:
                resectogram_view.show_plan_resectograms(
                    self.scene, plan_node, plan, case, selected=self.selected(plan_node)
                )
        finally:
            self._updating = False
        self.select(plan_node, min(self.selected(plan_node), self.count(plan_node) - 1))

    def warnings_of(self, plan_nodes, plan=None) -> list[str]:
        """The case's warnings, then the plan's (prefixed by their resection's name)."""
        plan_node = _plan_node(plan_nodes)
        plan = plan or self.plan_of(plan_node)
        case_warnings = list(self.scene_logic.case_of(plan_node).warnings)
        return list(dict.fromkeys(case_warnings + list(plan.warnings if plan else ())))

    # ------------------------------------------------------------- observers
    def _observe(self, plan_node, node, *, live: bool) -> None:
        self._stop_observing(node)
        if not live:
            return
        plan_id = plan_node.GetID()
        event = slicer.vtkMRMLMarkupsNode.PointModifiedEvent
        watched = [(node.GetNodeReference("controlNet"), weak_callback(self, "_on_net_edited", plan_id))]
        for role in ("referenceLine", "contourCurve"):
            marker = node.GetNodeReference(role)
            if marker is not None:
                watched.append((marker, weak_callback(self, "_on_reference_edited", plan_id)))
        self._observations[node.GetID()] = [(n, n.AddObserver(event, callback)) for n, callback in watched]

    def _stop_observing(self, node) -> None:
        for observed, tag in self._observations.pop(node.GetID(), []):
            observed.RemoveObserver(tag)

    def stop_observing(self) -> None:
        """Remove every observer this logic added."""
        for observations in self._observations.values():
            for observed, tag in observations:
                observed.RemoveObserver(tag)
        self._observations.clear()

    def _on_net_edited(self, plan_id: str) -> None:
        if self._updating or self.scene.GetNodeByID(plan_id) is None:
            return
        plan_node = self.scene.GetNodeByID(plan_id)
        index = self.selected(plan_node)
        outputs = self._outputs(self.resection_nodes(plan_node)[index])
        shape = self.plan_of(plan_node).resections[index].surface.control_points.shape[:2]
        net = adapters.control_net_from_markups(outputs["controlNet"], shape)
        adapters.set_model_polydata(outputs["controlPolygon"], display.control_polygon(net))  # at once
        if plan_node.GetAttribute(_PREFIX + "LiveUpdate") == "0":
            return
        self.scene_logic._debounce("multi:" + plan_id, lambda: self._run(plan_id, self.reevaluate))

    def _on_reference_edited(self, plan_id: str) -> None:
        if self._updating or self.scene.GetNodeByID(plan_id) is None:
            return
        plan_node = self.scene.GetNodeByID(plan_id)
        index = self.selected(plan_node)
        self.scene_logic._debounce(
            "multi:" + plan_id, lambda: self._run(plan_id, lambda p, **k: self.replan_resection(p, index, **k))
        )

    def _run(self, plan_id: str, action) -> None:
        plan_node = self.scene.GetNodeByID(plan_id)
        if plan_node is None:  # removed while the timer ran
            return
        try:
            action(plan_node, progress=self.scene_logic.progress)
        except LiverPlanError as exc:
            log.warning("re-evaluation of %s failed: %s", plan_node.GetName(), exc)
            adapters.fill_table(display.output_nodes(self.scene, plan_node).results_table, [("Evaluated", 0.0, "no: " + str(exc))])
            if self.scene_logic.on_error is not None:
                self.scene_logic.on_error(str(exc))


def is_multi(plan_node) -> bool:
    """True for a plan node with a resections table."""
    return plan_node is not None and plan_node.GetAttribute(_PREFIX + "Multi") == "1"


def _plan_node(plan_nodes):
    return getattr(plan_nodes, "plan_node", plan_nodes)


def _hide(node) -> None:
    if node is not None and node.GetDisplayNode() is not None:
        node.GetDisplayNode().SetVisibility(False)
