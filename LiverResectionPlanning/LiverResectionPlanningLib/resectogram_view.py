"""The resectogram in the scene: a 2D image node, and the smallest-margin point pair in 3D.

:func:`update_resectogram_nodes` computes the resectograms of a plan
(:func:`liverplan.outputs.resectogram.resectogram`) and writes, per resection,

- an RGB vector volume (one slice) holding the map of one quantity ("tumour" by default,
  or a vessel name) in the margin map's colours, with the in-liver outline, the crossings
  or the smallest-margin mark: shown in a slice view as a flat 2D image. Its geometry is
  the parameter square, not the patient: ``size`` pixels of ``pixel_mm`` each, column i
  at u = i / (size - 1) increasing towards the patient's left (the screen's right in an
  axial view), row j at v = j / (size - 1) increasing anteriorly (screen up);
- a markups line from the surface point of smallest margin to its closest tumour point
  (Slicer shows its length: the margin), converted from LPS by
  :mod:`LiverResectionPlanningLib.adapters`.

Nodes given are updated in place (a plan edit refreshes them); missing ones are created.
No qt: this runs in Slicer and with the slicer-core wheel.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import vtk
from vtk.util import numpy_support

from liverplan.errors import InputError
from liverplan.outputs.resectogram import Resectogram, resectogram

from . import adapters

__all__ = [
    "ResectogramNodes",
    "update_resectogram_nodes",
    "update_resectogram_volume",
    "update_margin_line",
    "image_ijk_to_ras",
    "show_in_slice_view",
    "show_plan_resectograms",
    "RESECTOGRAM_VIEW",
]

#: The slice view that shows the resectogram (Slicer's yellow view: the red view keeps
#: the patient's axial slices).
RESECTOGRAM_VIEW = "Yellow"

#: Colour of the smallest-margin line (white: apart from the margin map's colours).
MARGIN_LINE_RGB = (1.0, 1.0, 1.0)


@dataclass(frozen=True)
class ResectogramNodes:
    """The nodes showing one resection's resectogram, and the resectogram itself."""

    name: str
    volume: object
    margin_line: object
    resectogram: Resectogram


def image_ijk_to_ras(size: int, pixel_mm: float) -> np.ndarray:
    """The 4x4 IJK-to-RAS matrix of the resectogram image (u to the left, v anterior)."""
    matrix = np.eye(4)
    matrix[0, 0] = -float(pixel_mm)  # +i towards L: the screen's right in axial views
    matrix[1, 1] = float(pixel_mm)
    return matrix


def update_resectogram_volume(
    scene, rg: Resectogram, node=None, *, quantity: str = "tumour", size: int = 256, pixel_mm: float = 0.5
):
    """Write one quantity's map into an RGB vector volume node (created when None)."""
    if not (16 <= int(size) <= 2048) or not float(pixel_mm) > 0:
        raise InputError(f"the resectogram image needs 16 to 2048 pixels and a positive pixel size, got {size}, {pixel_mm}")
    rgb = rg.image(quantity, size=int(size))  # row 0 is v = 1
    if node is None:
        node = scene.AddNewNodeByClass("vtkMRMLVectorVolumeNode", f"{rg.name} resectogram")
        node.CreateDefaultDisplayNodes()
    adapters.check_untransformed(node)
    image = vtk.vtkImageData()
    image.SetDimensions(int(size), int(size), 1)
    # VTK's j runs along v: flip the rows (row 0 of the array is the top, v = 1).
    scalars = numpy_support.numpy_to_vtk(np.ascontiguousarray(rgb[::-1]).reshape(-1, 3), deep=True)
    scalars.SetName("RGB")
    image.GetPointData().SetScalars(scalars)
    matrix = vtk.vtkMatrix4x4()
    for i, row in enumerate(image_ijk_to_ras(int(size), float(pixel_mm))):
        for j, value in enumerate(row):
            matrix.SetElement(i, j, value)
    node.SetIJKToRASMatrix(matrix)
    node.SetAndObserveImageData(image)
    node.SetAttribute("LiverResectionPlanning.Resectogram", quantity)
    return node


def update_margin_line(scene, rg: Resectogram, node=None):
    """The closest surface-tumour point pair as a markups line (created when None)."""
    if node is None:
        node = scene.AddNewNodeByClass("vtkMRMLMarkupsLineNode", f"{rg.name} smallest margin")
        node.CreateDefaultDisplayNodes()
        display = node.GetDisplayNode()
        if display is not None:
            display.SetSelectedColor(*MARGIN_LINE_RGB)
            display.SetColor(*MARGIN_LINE_RGB)
    pair = np.array([rg.min_on_surface_mm, rg.min_on_tumour_mm])
    adapters.set_markups_points(node, pair, labels=("surface", f"tumour {rg.min_tumour_index + 1}"))
    node.SetAttribute("LiverResectionPlanning.MarginMm", f"{rg.min_margin_mm:.6g}")
    return node


def update_resectogram_nodes(
    scene,
    plan,
    case,
    *,
    nodes: list[ResectogramNodes] | None = None,
    quantity: str = "tumour",
    size: int = 256,
    pixel_mm: float = 0.5,
) -> list[ResectogramNodes]:
    """Compute a plan's resectograms and show each as an image and a margin line.

    Parameters
    ----------
    scene : vtkMRMLScene
    plan : ResectionPlan
    case : Case
        The plan's case (LPS).
    nodes : list of ResectogramNodes, optional
        The result of an earlier call: its nodes are updated in place, resection by
        resection (extra resections get new nodes).
    quantity : str
        "tumour" or a vessel name of the case.
    size, pixel_mm :
        Pixels per side of the image and their size in the scene.

    Returns
    -------
    list of ResectogramNodes, one per resection.
    """
    earlier = list(nodes or [])
    band = float(plan.parameters.margin_threshold_mm) + 10.0  # exact where the colours change
    shown = []
    for number, rg in enumerate(resectogram(plan, case, exact_within_mm=band)):
        previous = earlier[number] if number < len(earlier) else None
        volume = update_resectogram_volume(
            scene, rg, previous.volume if previous else None, quantity=quantity, size=size, pixel_mm=pixel_mm
        )
        line = update_margin_line(scene, rg, previous.margin_line if previous else None)
        shown.append(ResectogramNodes(rg.name, volume, line, rg))
    return shown



def show_in_slice_view(scene, volume_node, *, layout_name: str = RESECTOGRAM_VIEW) -> bool:
    """Show a resectogram image as the background of a slice view, filling the view.

    The image lies in the plane z = 0 (:func:`image_ijk_to_ras`): the view is set axial
    and centred on it. Returns False when the scene has no slice view of that name (a
    scene without a layout, as in scripts).
    """
    composites = scene.GetNodesByClass("vtkMRMLSliceCompositeNode")
    composite = next(
        (composites.GetItemAsObject(i) for i in range(composites.GetNumberOfItems())
         if composites.GetItemAsObject(i).GetLayoutName() == layout_name),
        None,
    )  # fmt: skip
    if composite is None:
        return False
    composite.SetBackgroundVolumeID(volume_node.GetID())
    slices = scene.GetNodesByClass("vtkMRMLSliceNode")
    for i in range(slices.GetNumberOfItems()):
        slice_node = slices.GetItemAsObject(i)
        if slice_node.GetLayoutName() == layout_name:
            bounds = [0.0] * 6
            volume_node.GetRASBounds(bounds)
            slice_node.SetOrientation("Axial")
            slice_node.JumpSliceByCentering(
                0.5 * (bounds[0] + bounds[1]), 0.5 * (bounds[2] + bounds[3]), 0.5 * (bounds[4] + bounds[5])
            )
            width = max(bounds[1] - bounds[0], bounds[3] - bounds[2])
            slice_node.SetFieldOfView(width, width, slice_node.GetFieldOfView()[2])
    return True


def show_plan_resectograms(scene, plan_node, plan, case, *, selected: int = 0, **options) -> list[ResectogramNodes]:
    """Update the resectograms of a plan node (nodes kept as its references
    ``resectogram`` and ``smallestMargin``, one per resection) and show the selected
    resection's image in the resectogram slice view. ``options``: those of
    :func:`update_resectogram_nodes` (quantity, size, pixel_mm)."""
    earlier = []
    for i in range(plan_node.GetNumberOfNodeReferences("resectogram")):
        volume = plan_node.GetNthNodeReference("resectogram", i)
        line = plan_node.GetNthNodeReference("smallestMargin", i)
        if volume is not None and line is not None:
            earlier.append(ResectogramNodes(volume.GetName(), volume, line, None))
    shown = update_resectogram_nodes(scene, plan, case, nodes=earlier, **options)
    for extra in earlier[len(shown):]:  # resections removed since
        scene.RemoveNode(extra.volume)
        scene.RemoveNode(extra.margin_line)
    plan_node.RemoveNodeReferenceIDs("resectogram")
    plan_node.RemoveNodeReferenceIDs("smallestMargin")
    for nodes in shown:
        plan_node.AddNodeReferenceID("resectogram", nodes.volume.GetID())
        plan_node.AddNodeReferenceID("smallestMargin", nodes.margin_line.GetID())
    if shown:
        show_in_slice_view(scene, shown[min(max(selected, 0), len(shown) - 1)].volume)
    return shown
