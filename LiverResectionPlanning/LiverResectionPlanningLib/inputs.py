"""Input nodes of a plan: a liverplan case shown in the scene, and a case read from nodes.

Liver, tumours and vessels come as models or segmentations; a labelmap volume can carry the
volumetry reference. Geometry passes through :mod:`LiverResectionPlanningLib.adapters`
(RAS in the scene, LPS in the returned :class:`liverplan.Case`).
"""

from __future__ import annotations

import vtk

from liverplan import Case
from liverplan.cases.case import checked_case
from liverplan.errors import InputError
from liverplan.kernels.geometry import split_regions

from . import adapters

__all__ = ["add_case", "add_segmentation", "case_from_nodes", "as_list"]


def add_case(scene, case: Case, *, name: str | None = None) -> dict:
    """Show a liverplan case in the scene (e.g. the phantom) and return its input nodes.

    The liver becomes a model, the tumours one model (each separate part one tumour),
    the vessels a segmentation with one segment per vessel: the node kinds surgeons
    usually bring; a case's labelmap becomes a labelmap volume. Returns
    ``{"liver": node, "tumours": node, "vessels": node or None, "labelmap": node or None}``.
    """
    prefix = name or case.name
    liver = _new_model(scene, f"{prefix} liver", case.liver, (0.85, 0.55, 0.45), opacity=0.35)
    tumours = None
    if case.tumours:
        append = vtk.vtkAppendPolyData()
        for tumour in case.tumours:
            append.AddInputData(tumour)
        append.Update()
        tumours = _new_model(scene, f"{prefix} tumours", append.GetOutput(), (0.95, 0.85, 0.2))
    vessels = None
    if case.vessels:
        vessels = scene.AddNewNodeByClass("vtkMRMLSegmentationNode", f"{prefix} vessels")
        vessels.CreateDefaultDisplayNodes()
        vessels.GetSegmentation().SetSourceRepresentationName("Closed surface")
        for vessel, mesh in case.vessels.items():
            vessels.AddSegmentFromClosedSurfaceRepresentation(
                adapters.ras_polydata(mesh), vessel, (0.3, 0.45, 0.9), vessel
            )
    labelmap = None
    if case.liver_label is not None:
        labelmap = scene.AddNewNodeByClass("vtkMRMLLabelMapVolumeNode", f"{prefix} labelmap")
        adapters.update_volume_node_from_image(labelmap, case.liver_label)
        labelmap.CreateDefaultDisplayNodes()
    return {"liver": liver, "tumours": tumours, "vessels": vessels, "labelmap": labelmap}


def _new_model(scene, name: str, polydata_lps, colour, *, opacity: float = 1.0):
    node = scene.AddNewNodeByClass("vtkMRMLModelNode", name)
    adapters.set_model_polydata(node, polydata_lps)
    node.CreateDefaultDisplayNodes()
    display = node.GetDisplayNode()
    display.SetColor(*colour)
    display.SetOpacity(opacity)
    return node


def case_from_nodes(
    liver,
    tumours=(),
    vessels=(),
    *,
    liver_segment_id=None,
    tumour_segment_ids=None,
    vessel_segment_ids=None,
    vessel_roles=None,
    labelmap=None,
    name: str | None = None,
) -> Case:
    """A :class:`liverplan.Case` (LPS) from scene nodes.

    Parameters
    ----------
    liver : vtkMRMLModelNode or vtkMRMLSegmentationNode
        With a segmentation, ``liver_segment_id`` names the liver segment (ID or name).
    tumours, vessels : node or sequence of nodes
        Model nodes (a model holding several separate tumours gives one tumour each),
        or segmentation nodes with ``tumour_segment_ids`` / ``vessel_segment_ids``
        (None: every segment except the liver's).
    vessel_roles : dict, optional
        ``{"portal": [segment IDs], "hepatic": [segment IDs]}`` for segmentation vessel
        nodes (replaces ``vessel_segment_ids``): a vessel is named by its role, or
        "role segment-name" when a role has several segments.
    labelmap : vtkMRMLLabelMapVolumeNode, optional
        Volumetry reference with liverplan's labels (0, 1 parenchyma, 2 + i tumours).

    Returns
    -------
    Case
        Checked by :func:`liverplan.cases.case.checked_case` like a case read from files:
        meshes oriented outward (repairs listed in ``case.warnings``).

    Raises
    ------
    InputError
        A liver that overlaps itself, a tumour or vessel entirely outside the liver.
    """
    if liver is None:
        raise InputError("choose the liver (a model or a segmentation) first")
    if _is_segmentation(liver):
        liver_mesh = adapters.polydata_from_segment(liver, _single_segment(liver, liver_segment_id))
    else:
        liver_mesh = adapters.polydata_from_model_node(liver)
    tumour_meshes = []
    for node in as_list(tumours):
        tumour_meshes += [
            m for _, m in _meshes_of(node, tumour_segment_ids, liver, liver_segment_id, split=True)
        ]
    vessel_meshes = {}
    for node in as_list(vessels):
        if vessel_roles is not None and _is_segmentation(node):
            vessel_meshes.update(_role_meshes(node, vessel_roles))
        else:
            vessel_meshes.update(_meshes_of(node, vessel_segment_ids, liver, liver_segment_id))
    label = adapters.image_from_volume_node(labelmap) if labelmap is not None else None
    case = Case(
        name=name or liver.GetName(),
        liver=liver_mesh,
        tumours=tumour_meshes,
        vessels=vessel_meshes,
        liver_label=label,
    )
    # The checks of cases read from files: orientation repaired, tumours and vessels in
    # the liver, no self-overlapping liver (warnings in case.warnings, refusals raised).
    return checked_case(case)


def _meshes_of(node, segment_ids, liver, liver_segment_id, *, split: bool = False) -> list:
    """(name, LPS mesh) pairs of a model node (split into its parts) or of segments."""
    if _is_segmentation(node):
        ids = adapters.segment_ids(node, segment_ids)
        if node is liver:
            ids = [s for s in ids if s != _single_segment(liver, liver_segment_id)]
        segmentation = node.GetSegmentation()
        return [(segmentation.GetSegment(s).GetName(), adapters.polydata_from_segment(node, s)) for s in ids]
    mesh = adapters.polydata_from_model_node(node)
    parts = split_regions(mesh, min_volume_mm3=1.0) if split else [mesh]
    return [(node.GetName() + (f" {i + 1}" if len(parts) > 1 else ""), part) for i, part in enumerate(parts)]


def _role_meshes(node, vessel_roles: dict) -> list:
    """(name, LPS mesh) pairs of the segments given a vessel role."""
    pairs = []
    for role, ids in vessel_roles.items():
        ids = adapters.segment_ids(node, list(ids or ()))
        for segment_id in ids:
            name = node.GetSegmentation().GetSegment(segment_id).GetName()
            pairs.append((role if len(ids) == 1 else f"{role} {name}", adapters.polydata_from_segment(node, segment_id)))
    return pairs


def as_list(nodes) -> list:
    """A node, a sequence of nodes or None, as a list of nodes."""
    if nodes is None:
        return []
    if isinstance(nodes, (list, tuple)):
        return [n for n in nodes if n is not None]
    return [nodes]


def _is_segmentation(node) -> bool:
    return node is not None and node.IsA("vtkMRMLSegmentationNode")


def _single_segment(segmentation_node, segment_id) -> str:
    if segment_id is None:
        ids = adapters.segment_ids(segmentation_node)
        if len(ids) != 1:
            raise InputError(
                f"the segmentation '{segmentation_node.GetName()}' has {len(ids)} segments: choose the liver segment"
            )
        return ids[0]
    return adapters.segment_ids(segmentation_node, [segment_id])[0]


def add_segmentation(scene, meshes: dict, *, name: str = "Segmentation"):
    """One segmentation node holding closed LPS meshes as segments named by the dict's keys
    (how most users hold liver, tumours and vessels)."""
    node = scene.AddNewNodeByClass("vtkMRMLSegmentationNode", name)
    node.CreateDefaultDisplayNodes()
    node.GetSegmentation().SetSourceRepresentationName("Closed surface")
    for segment_name, mesh in meshes.items():
        node.AddSegmentFromClosedSurfaceRepresentation(adapters.ras_polydata(mesh), segment_name)
    return node
