"""The panel's parameter node read and written as the scene logic needs it.

``parameters`` is the module's parameter node wrapper (``LiverResectionPlanningParameterNode``):
these functions only read and write its fields, so the module file stays a thin panel.
"""

from __future__ import annotations

import slicer

from liverplan import LiverPlanError
from liverplan.errors import InputError

__all__ = [
    "plan_options", "plan_summary", "segment_choices", "store_segment_choices", "parse_tumours", "add_resection",
    "resection_rows", "fill_resections_table", "edit_resection", "SEGMENT_SELECTORS", "show_segment_selectors",
    "load_phantom",
]  # fmt: skip

#: (widget name, role, parameter field) of the panel's segment selectors.
SEGMENT_SELECTORS = (
    ("liverSegmentSelector", "liver", "liverSegmentId"),
    ("tumourSegmentsSelector", "tumours", "tumourSegmentIds"),
    ("portalSegmentsSelector", "portal", "portalSegmentIds"),
    ("hepaticSegmentsSelector", "hepatic", "hepaticSegmentIds"),
)

_CHOICE_FIELDS = (("tumours", "tumourSegmentIds"), ("portal", "portalSegmentIds"), ("hepatic", "hepaticSegmentIds"))


def plan_options(parameters) -> dict:
    """Keyword options of :func:`liverplan.plan_resection` from the panel."""
    count = parameters.controlPointsPerDirection
    return {
        "method": parameters.method,
        "contour_points": parameters.contourPoints,
        "power": parameters.efaPower,
        "grid": (parameters.gridSize, parameters.gridSize),
        "surface": parameters.surfaceType,
        "degree": (parameters.degree, parameters.degree),
        "n_control": None if parameters.surfaceType == "bezier" else (count, count),
        "spacing_mm": None if parameters.volumetryLabelmap else parameters.voxelSizeMm,
        "margin_threshold_mm": parameters.marginThresholdMm,
    }


def segment_choices(parameters) -> dict:
    """``{"liver": [id] or [], "tumours": [...], "portal": [...], "hepatic": [...]}``."""
    choices = {"liver": [parameters.liverSegmentId] if parameters.liverSegmentId else []}
    choices.update({role: list(getattr(parameters, field)) for role, field in _CHOICE_FIELDS})
    return choices


def store_segment_choices(parameters, choices: dict, *, done=None) -> None:
    """Write segment choices (roles missing from ``choices`` are kept) in one modification."""
    with slicer.util.NodeModify(parameters):
        if choices.get("liver") is not None:
            liver = choices["liver"]
            parameters.liverSegmentId = liver if isinstance(liver, str) else (list(liver) or [""])[0]
        for role, field in _CHOICE_FIELDS:
            if choices.get(role) is not None:
                setattr(parameters, field, list(choices[role]))
        if done is not None:
            parameters.segmentDefaultsGivenFor = list(done)


def plan_summary(scene_logic, plan_node) -> dict:
    """``{"table": results table node or None, "status": str}`` of a plan node: evaluated
    or not, then the warnings of its case and of its plan (the panel's plan warnings).
    ``scene_logic``: the scene logic, or the resections table logic for its plans."""
    if plan_node is None:
        return {"table": None, "status": ""}
    try:
        nodes = scene_logic.nodes_of(plan_node)
        plan = scene_logic.plan_of(nodes)
    except LiverPlanError as error:  # e.g. a plan node whose text was edited by hand
        return {"table": None, "status": str(error)}
    if plan is None:  # a resections table without resections
        return {"table": nodes.results_table, "status": "Add a resection."}
    status = "Evaluated." if plan.evaluated else "Surface edited: press Compute volumes."
    warnings = scene_logic.warnings_of(nodes, plan)
    if warnings:
        status += " Warnings: " + "; ".join(warnings)
    return {"table": nodes.results_table, "status": status}


def parse_tumours(text: str) -> list[int] | None:
    """The tumours typed in the panel, numbered from 1 ("1, 3"), as 0-based indices;
    None for an empty field (a sphere then takes the tumours inside it)."""
    parts = [p.strip() for p in str(text or "").replace(";", ",").split(",") if p.strip()]
    if not parts:
        return None
    if not all(p.isdigit() and int(p) >= 1 for p in parts):
        raise InputError(f"tumours: give numbers from 1, separated by commas (e.g. 1,3), not {text!r}")
    return sorted({int(p) - 1 for p in parts})


def add_resection(table, parameters, inputs: dict, *, progress=None):
    """Add a resection from the panel (reference line or closed curve, its name and
    tumours) to the plan's resections table; a plan without one gets a new table plan
    (``parameters.plan`` then names it). Returns the resection node."""
    from .resection_table import is_multi

    options = {k: v for k, v in plan_options(parameters).items() if k != "method"}
    plan = parameters.plan
    if not is_multi(plan):
        plan = table.create(
            inputs, labelmap=parameters.volumetryLabelmap, margin_uncertainty_mm=parameters.marginUncertaintyMm,
            **options,
        ).plan_node  # fmt: skip
        table.set_live_update(plan, parameters.liveUpdate)
    sphere = parameters.method == "sphere"
    node = table.add_resection(
        plan, reference_line=parameters.referenceLine if sphere else None,
        closed_curve=None if sphere else parameters.contourCurve, tumours=parse_tumours(parameters.resectionTumours),
        name=parameters.resectionName.strip(), progress=progress,
    )  # fmt: skip
    parameters.plan = plan
    return node


def resection_rows(table, plan_node) -> list[tuple]:
    """(name, method, tumours numbered from 1, (r, g, b), selected) per resection of a
    plan with a resections table; [] for other plans."""
    from .resection_table import is_multi

    if not is_multi(plan_node):
        return []
    return [
        (r.name, r.method, ", ".join(str(t + 1) for t in r.tumours), r.colour, r.selected)
        for r in table.rows(plan_node)
    ]


def fill_resections_table(widget, rows) -> None:
    """Write :func:`resection_rows` into the panel's QTableWidget (name cell in the
    resection's colour, the selected row selected)."""
    import qt  # Slicer's PythonQt: only the panel calls this

    widget.setColumnCount(3)
    widget.setHorizontalHeaderLabels(["Resection", "Method", "Tumours"])
    widget.setRowCount(len(rows))
    for row, (name, method, tumours, colour, selected) in enumerate(rows):
        for column, text in enumerate((name, method, tumours)):
            widget.setItem(row, column, qt.QTableWidgetItem(text))
        widget.item(row, 0).setBackground(qt.QColor.fromRgbF(*colour))
        if selected:
            widget.selectRow(row)


def edit_resection(table, parameters, action: str, index: int) -> None:
    """"remove", "rename" (to ``parameters.resectionName``) or "select" resection ``index``
    (0-based; -1, no row chosen, is refused) of the panel's plan."""
    if index is None or index < 0:
        raise InputError("choose a resection in the table first")
    if action == "remove":
        table.remove_resection(parameters.plan, index)
    elif action == "rename":
        table.rename_resection(parameters.plan, index, parameters.resectionName)
    elif action == "select":
        table.select(parameters.plan, index)
    else:
        raise InputError(f"unknown resection action {action!r} (remove, rename, select)")


def show_segment_selectors(ui, nodes: dict, parameters) -> None:
    """Show a segment selector per role whose node is a segmentation, with its choice."""
    for name, role, field in SEGMENT_SELECTORS:
        selector, node = getattr(ui, name), nodes[role]
        is_segmentation = node is not None and node.IsA("vtkMRMLSegmentationNode")
        selector.visible = is_segmentation
        if is_segmentation:
            if selector.currentNode() is not node:
                selector.setCurrentNode(node)
            value = getattr(parameters, field)
            if role == "liver":
                selector.setCurrentSegmentID(value)
            else:
                selector.setSelectedSegmentIDs(list(value))


def load_phantom(scene_logic, parameters) -> dict:
    """Add the synthetic liver (ellipsoid, one tumour, two vessels) and select it."""
    from liverplan.cases.phantom import ellipsoid_case

    nodes = scene_logic.add_case(ellipsoid_case(resolution=128), name="Phantom")
    with slicer.util.NodeModify(parameters):
        parameters.liver, parameters.tumours = nodes["liver"], nodes["tumours"]
        parameters.vessels, parameters.volumetryLabelmap = nodes["vessels"], nodes["labelmap"]
    return nodes
