"""Slicer side of the liver resection planning: MRML nodes <-> liverplan objects.

``adapters``: conversions between MRML nodes (RAS) and liverplan meshes, images and
points (LPS); the only place where the frame changes.
``scene``: :class:`~LiverResectionPlanningLib.scene.ResectionPlanningSceneLogic`, which
computes plans from scene nodes and keeps their output nodes up to date.

Imports slicer's MRML classes and vtk, never qt, so it runs in plain Python with the
slicer-core wheel as well as inside Slicer.
"""
