"""Observer callbacks of the scene logic on real MRML (slicer-core wheel): they reach the
logic for a node's edits, and ignore events fired while Python's collector runs (its
scenes and nodes may then be half destroyed)."""

from __future__ import annotations

import pytest

from .conftest import slicer_or_skip

slicer = slicer_or_skip()
pytestmark = pytest.mark.slicer

from LiverResectionPlanningLib import observers  # noqa: E402  (needs slicer)


class _Logic:
    def __init__(self, scene):
        self.scene = scene
        self.edits = []

    def edited(self, name):
        self.edits.append(name)


def test_callbacks_reach_the_logic_but_not_while_the_collector_runs():
    scene = slicer.vtkMRMLScene()
    logic = _Logic(scene)
    node = scene.AddNewNodeByClass("vtkMRMLMarkupsFiducialNode")
    node.AddControlPoint(0.0, 0.0, 0.0)
    tag = node.AddObserver(slicer.vtkMRMLMarkupsNode.PointModifiedEvent, observers.weak_callback(logic, "edited", "a"))
    node.SetNthControlPointPosition(0, 1.0, 2.0, 3.0)
    assert logic.edits == ["a"]
    observers._on_collection("start", {})
    try:
        node.SetNthControlPointPosition(0, 2.0, 2.0, 3.0)
    finally:
        observers._on_collection("stop", {})
    assert logic.edits == ["a"]
    node.SetNthControlPointPosition(0, 3.0, 2.0, 3.0)
    assert logic.edits == ["a", "a"]
    node.RemoveObserver(tag)
