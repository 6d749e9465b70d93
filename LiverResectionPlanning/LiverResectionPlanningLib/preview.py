"""What follows a drag of the control net: the surface mesh and its margin colours.

Volumes, exact margins and vessel contacts wait for the end of the drag (the scene logic
debounces them). While the mouse moves, :class:`DragPreviews` keeps one
:class:`liverplan.stages.preview.DragPreview` per plan: the scene logic builds it with
:meth:`DragPreviews.prepare` when it shows a planned or evaluated plan (its tumour
distance fields take about 2 s on liver-case-a, once per case), so the first move of a
drag costs what the others cost: milliseconds (docs/performance.md). It is rebuilt when
the case, the margin threshold or the uncertainty band change.
"""

from __future__ import annotations

import vtk

from liverplan.stages.preview import DragPreview

__all__ = ["PREVIEW_RESOLUTION", "DragPreviews"]

#: Samples (u, v) of the preview mesh: coarser than an evaluation, enough to see the shape.
PREVIEW_RESOLUTION = (60, 60)


class DragPreviews:
    """The drag preview of each plan (keyed by the plan node's ID)."""

    def __init__(self) -> None:
        self._previews: dict[str, tuple[object, float, float, DragPreview]] = {}
        self._grids: dict[str, vtk.vtkPolyData] = {}
        #: DragPreview objects built so far (each builds or reuses its tumours' fields).
        self.builds = 0

    def prepare(self, plan_id: str, plan, case, *, uncertainty_mm: float) -> None:
        """Build the preview of a plan before its first move (or bring it to the plan's
        surface): what :meth:`show` would build at the first move of a drag."""
        self.show(plan_id, plan, case, uncertainty_mm=uncertainty_mm)

    def show(self, plan_id: str, plan, case, *, uncertainty_mm: float) -> vtk.vtkPolyData:
        """The mesh (LPS) of ``plan.surface`` with ``DistanceToTumour_mm`` and ``MarginRisk``
        point arrays (none without tumours), the same object on every move of a plan."""
        if not case.tumours:
            grid = plan.surface.mesh(PREVIEW_RESOLUTION, into=self._grids.get(plan_id))
            self._grids[plan_id] = grid
            return grid
        threshold = float(plan.parameters.margin_threshold_mm)
        cached = self._previews.get(plan_id)
        if cached is None or cached[0] is not case or cached[1:3] != (threshold, float(uncertainty_mm)):
            drag = DragPreview(plan, case, uncertainty_mm=uncertainty_mm, resolution=PREVIEW_RESOLUTION)
            self.builds += 1
            self._previews[plan_id] = (case, threshold, float(uncertainty_mm), drag)
            return drag.result.mesh
        return cached[3].set_surface(plan.surface).mesh

    def forget(self, plan_id: str | None = None) -> None:
        """Drop the preview of one plan (None: of every plan)."""
        for store in (self._previews, self._grids):
            if plan_id is None:
                store.clear()
            else:
                store.pop(plan_id, None)

