"""Fixtures for the Slicer-side tests: real MRML scenes from the slicer-core wheel.

Every test module here starts with :func:`slicer_or_skip`, so the whole folder skips with
a visible reason when the wheel is missing (or when an unrelated package named ``slicer``
is installed in its place).
"""

from __future__ import annotations

import pytest


def slicer_or_skip():
    """The slicer-core ``slicer`` package, or a module-level skip saying why."""
    try:
        import slicer
    except ImportError as exc:
        pytest.skip(f"needs MRML from the slicer-core wheel ({exc})", allow_module_level=True)
    if not hasattr(slicer, "vtkMRMLScene"):
        pytest.skip(
            "the 'slicer' package found is not slicer-core (it has no vtkMRMLScene)", allow_module_level=True
        )
    return slicer


@pytest.fixture
def scene():
    """An empty MRML scene set up as Slicer sets up its own (a selection node, the
    storage node classes and segmentation conversion rules the planning needs)."""
    slicer = slicer_or_skip()
    from LiverResectionPlanningLib.adapters import ensure_scene_support

    mrml_scene = slicer.vtkMRMLScene()
    selection = slicer.vtkMRMLSelectionNode()
    selection.SetSingletonTag("Singleton")
    mrml_scene.AddNode(selection)
    ensure_scene_support(mrml_scene)
    yield mrml_scene
    mrml_scene.Clear(1)
