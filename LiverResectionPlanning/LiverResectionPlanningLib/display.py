"""The output nodes of a plan and how they show it.

One plan has a plan node (a text node with the plan JSON) whose node references name its
output nodes (:data:`OUTPUT_CLASSES`); this module creates missing outputs, styles them
and writes the plan's geometry and numbers into them. Geometry arrives in LPS and goes
through :mod:`LiverResectionPlanningLib.adapters`, the only place where the frame changes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import SimpleITK as sitk
import slicer
import vtk
from vtk.util import numpy_support

from liverplan.errors import InputError
from liverplan.kernels.geometry import polydata_from_arrays
from liverplan.stages.margins import DISTANCE_ARRAY, risk_colours

from . import adapters

__all__ = [
    "OUTPUT_CLASSES",
    "MARGIN_ARRAY",
    "PlanNodes",
    "output_nodes",
    "show_margin_map",
    "style_markups",
    "clipped_to_liver",
    "show_result_parts",
    "show_control_net",
    "show_results",
    "margin_color_table",
    "control_polygon",
    "result_rows",
]

#: Output roles (node references of the plan node) -> (MRML class, name suffix).
OUTPUT_CLASSES = {
    "resectionModel": ("vtkMRMLModelNode", "surface"),
    "contourModel": ("vtkMRMLModelNode", "contour"),
    "controlNet": ("vtkMRMLMarkupsFiducialNode", "control net"),
    "controlPolygon": ("vtkMRMLModelNode", "control polygon"),
    "resultsTable": ("vtkMRMLTableNode", "results"),
    "resultSegmentation": ("vtkMRMLSegmentationNode", "volumes"),
    "marginColors": ("vtkMRMLProceduralColorNode", "margin colours"),
}
#: Point array of the surface mesh holding the signed distance to the nearest tumour (mm).
MARGIN_ARRAY = DISTANCE_ARRAY


@dataclass(frozen=True)
class PlanNodes:
    """The plan node (a text node with the plan JSON) and its output nodes."""

    plan_node: object
    resection_model: object
    contour_model: object
    control_net: object
    control_polygon: object
    results_table: object
    result_segmentation: object
    margin_colors: object


def output_nodes(scene, plan_node) -> PlanNodes:
    """The output nodes of a plan node, creating (and styling) the missing ones."""
    found = {}
    for role, (class_name, suffix) in OUTPUT_CLASSES.items():
        node = plan_node.GetNodeReference(role)
        if node is None:
            node = scene.AddNewNodeByClass(class_name, f"{plan_node.GetName()} {suffix}")
            if node.IsA("vtkMRMLDisplayableNode"):
                node.CreateDefaultDisplayNodes()
                _style(role, node.GetDisplayNode())
            plan_node.SetNodeReferenceID(role, node.GetID())
        found[role] = node
    return PlanNodes(plan_node, *(found[role] for role in OUTPUT_CLASSES))


def clipped_to_liver(mesh_lps, case, *, spacing_mm=None) -> vtk.vtkPolyData:
    """The part of the surface mesh inside the liver, for display, with its point arrays.

    The liver is the case's volumetry label image at ``spacing_mm`` (what the volumes
    count), interpolated linearly at the mesh points: the cut is within a voxel of the
    liver surface and costs a fraction of an exact clip (which the margins use).
    """
    from scipy.ndimage import map_coordinates

    from liverplan.kernels.geometry import points_of

    label = case.labelmap(spacing_mm)
    inside = (sitk.GetArrayViewFromImage(label) > 0).astype(np.float32)  # (z, y, x)
    direction = np.asarray(label.GetDirection(), dtype=np.float64).reshape(3, 3)
    offsets = points_of(mesh_lps) - np.asarray(label.GetOrigin())
    index_xyz = np.linalg.solve(direction * np.asarray(label.GetSpacing()), offsets.T)
    values = map_coordinates(inside, index_xyz[::-1], order=1, mode="constant", cval=0.0)
    copy = vtk.vtkPolyData()
    copy.DeepCopy(mesh_lps)
    active = copy.GetPointData().GetScalars()
    name = active.GetName() if active is not None else None
    clip_values = numpy_support.numpy_to_vtk(0.5 - values, deep=True)
    clip_values.SetName("_inside")
    copy.GetPointData().AddArray(clip_values)  # added, not set as scalars: that would replace the distances
    copy.GetPointData().SetActiveScalars("_inside")
    clip = vtk.vtkClipPolyData()
    clip.SetInputData(copy)
    clip.SetValue(0.0)
    clip.InsideOutOn()
    clip.Update()
    output = clip.GetOutput()
    output.GetPointData().RemoveArray("_inside")
    if name:
        output.GetPointData().SetActiveScalars(name)
    return output


def style_markups(node, *, colour=None) -> None:
    """Points a surgeon drags freely and cannot add or delete by a stray click.

    Slicer's default snap mode ("to visible surface") would pull a dragged point onto the
    liver or the resection surface; points stay visible behind surfaces (occluded
    visibility) so P_I inside the liver can be seen and picked.
    """
    node.SetFixedNumberOfControlPoints(True)
    display = node.GetDisplayNode()
    if display is None:
        node.CreateDefaultDisplayNodes()
        display = node.GetDisplayNode()
    display.SetSnapMode(slicer.vtkMRMLMarkupsDisplayNode.SnapModeUnconstrained)
    display.SetOccludedVisibility(True)
    display.SetOccludedOpacity(0.6)
    if colour is not None:
        display.SetSelectedColor(*colour)


def show_result_parts(nodes: PlanNodes, *, resected: bool = True, remnant: bool = True, opacity: float = 0.4) -> None:
    """Show or hide the resected part and the remnant in 3D and in the slice views."""
    display = nodes.result_segmentation.GetDisplayNode()
    if display is None:
        return
    display.SetOpacity3D(float(opacity))
    segmentation = nodes.result_segmentation.GetSegmentation()
    for segment_id, visible in (("Resected", resected), ("Remnant", remnant)):
        if segmentation.GetSegment(segment_id) is not None:
            display.SetSegmentVisibility(segment_id, bool(visible))


def _style(role: str, display) -> None:
    if role == "contourModel":
        display.SetColor(0.1, 0.9, 0.9)
        display.SetLineWidth(3.0)
        display.SetVisibility2D(True)  # the contour in the slice views
    elif role == "controlNet":
        style_markups(display.GetDisplayableNode(), colour=(0.95, 0.6, 0.1))
    elif role == "controlPolygon":  # the net drawn as a grid
        display.SetColor(0.95, 0.6, 0.1)
        display.SetLineWidth(2.0)
    elif role == "resultSegmentation":
        display.SetOpacity3D(0.4)
    elif role == "resectionModel":
        display.SetBackfaceCulling(False)
        display.SetVisibility2D(True)


def show_margin_map(nodes: PlanNodes, mesh_lps, threshold_mm: float, uncertainty_mm: float) -> None:
    """Show the surface mesh coloured by its distance to the tumour (when it has one)."""
    adapters.set_model_polydata(nodes.resection_model, mesh_lps)
    top = margin_color_table(nodes.margin_colors, threshold_mm, uncertainty_mm)
    display = nodes.resection_model.GetDisplayNode()
    has_margins = mesh_lps.GetPointData().GetArray(MARGIN_ARRAY) is not None
    display.SetScalarVisibility(has_margins)
    if has_margins:
        display.SetActiveScalarName(MARGIN_ARRAY)
        display.SetAndObserveColorNodeID(nodes.margin_colors.GetID())
        display.SetScalarRangeFlag(slicer.vtkMRMLDisplayNode.UseManualScalarRange)
        display.SetScalarRange(-1.0, top)


def show_control_net(nodes: PlanNodes, net_lps) -> None:
    """Show the control net as labelled markups points and as its polygon."""
    net = np.asarray(net_lps, dtype=np.float64)
    adapters.set_control_net(nodes.control_net, net)
    adapters.set_model_polydata(nodes.control_polygon, control_polygon(net))


def show_results(nodes: PlanNodes, plan) -> None:
    """Write the results table; replace the "Resected" / "Remnant" segments when the plan
    carries its volumetry masks (a plan read from a file does not until re-evaluated)."""
    adapters.fill_table(nodes.results_table, result_rows(plan))
    volumetry = plan.volumetry
    if volumetry is None:
        return
    segmentation = nodes.result_segmentation
    for segment_id, mask, colour in (
        ("Resected", volumetry.resected_mask, (0.9, 0.3, 0.3)),
        ("Remnant", volumetry.remnant_mask, (0.4, 0.7, 0.9)),
    ):
        if segmentation.GetSegmentation().GetSegment(segment_id) is not None:
            segmentation.GetSegmentation().RemoveSegment(segment_id)
        segmentation.AddSegmentFromBinaryLabelmapRepresentation(
            adapters.oriented_image_from_mask(mask), segment_id, colour, segment_id
        )
    # The 3D view shows a segmentation's closed surface, made here once per evaluation.
    nodes.result_segmentation.CreateClosedSurfaceRepresentation()


def margin_color_table(node, threshold_mm: float, uncertainty_mm: float) -> float:
    """Set a procedural colour node to the margin map's colours; returns a display range top.

    The colours are :func:`liverplan.stages.margins.risk_colours` (steps, by signed distance d to
    the nearest tumour in mm): dark red inside a tumour (d < 0), red below the margin
    (d < threshold), yellow in the uncertainty band (threshold <= d < threshold +
    uncertainty: margins that segmentation or registration errors of that size could
    make insufficient), green beyond. The steps map absolute distances, whatever the
    display range.
    """
    threshold, band = float(threshold_mm), float(uncertainty_mm)
    if threshold < 0 or band < 0:
        raise InputError("the margin threshold and uncertainty must not be negative")
    node.SetAndObserveColorTransferFunction(risk_colours(threshold_mm=threshold, uncertainty_mm=band))
    return threshold + 2.0 * max(band, 1.0)


def control_polygon(net) -> vtk.vtkPolyData:
    """The control net's polygon: one polyline per row and per column (LPS)."""
    net = np.asarray(net, dtype=np.float64)
    rows, cols = net.shape[:2]
    index = np.arange(rows * cols).reshape(rows, cols)
    return polydata_from_arrays(net.reshape(-1, 3), lines=[*index, *index.T])


def result_rows(plan) -> list[tuple[str, float, str]]:
    """(quantity, value, unit) rows of the results table; an unevaluated plan says so."""
    rows = [("Evaluated", 1.0 if plan.evaluated else 0.0, "yes = 1")]
    if plan.volumes is not None:
        volumes = plan.volumes
        rows += [
            ("Resected volume", volumes["resected_ml"], "ml"),
            ("Remnant volume", volumes["remnant_ml"], "ml"),
            ("Total liver volume", volumes["total_ml"], "ml"),
            ("Remnant percentage", volumes["remnant_percent"], "%"),
        ]
    for index, margin in enumerate(plan.margins):
        rows.append((f"Safety margin, tumour {index + 1}", margin.min_mm, "mm"))
        rows.append((f"Cuts tumour {index + 1}", 1.0 if margin.cuts_tumour else 0.0, "yes = 1"))
    for contact in plan.vessel_contacts:
        rows.append(
            (f"Vessel crossing, {contact.vessel} {contact.index + 1}", contact.calibre_mm, "mm calibre")
        )
    rows.append(("Margin threshold", plan.parameters.margin_threshold_mm, "mm"))
    return rows
