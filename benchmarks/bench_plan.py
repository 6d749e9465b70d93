"""End-to-end planning: plan_resection, re-evaluation after an edit, the drag preview, the cold command.

Re-evaluation is timed with the case's structures reused between edits (what a drag
does) and with those caches emptied before each call (as every call was before);
benchmarks/bench_reevaluate.py times it against the d007f09 distance and margins. The preview of a control-point move is timed against what a
frame cost before: the edit, a new mesh and the exact margin map of every vertex.

The liver-case-a plan uses the sphere of Testing/core/test_cli.py (external point 60 mm
from the tumour's centre along the paper's direction, the sphere holding the tumour with
a 10 mm margin, EFA power 0.99), at 1 mm voxels.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from vtk.util import numpy_support

from liverplan import contour, distance, geometry, labelmaps, layouts, margins, phantom, plan_resection
from liverplan import preview as preview_module
from liverplan.stages.preview import DragPreview

ROOT = Path(__file__).resolve().parents[1]


def _case_dir() -> Path | None:
    folder = Path(os.environ.get("LIVERPLAN_DATA", ROOT.parent / "shared" / "data"))
    case_dir = folder / "liver-case-a"
    return case_dir if (case_dir / "liver.vtk").is_file() else None


def case_a_reference_points(case):
    """The sphere used for liver-case-a in tests and benchmarks (see the module docstring)."""
    _, p_external = contour.initial_reference_points(case.liver, case.tumours)
    centre = geometry.centre_of_mass(case.tumours[0])
    direction = (p_external - centre) / np.linalg.norm(p_external - centre)
    p_external = centre + 60.0 * direction
    radius = np.linalg.norm(geometry.points_of(case.tumours[0]) - p_external, axis=1).max() + 10.0
    return p_external - radius * direction, p_external


def _cold_command(case_dir: Path, p_internal, p_external):
    def run():
        with tempfile.TemporaryDirectory() as folder:
            subprocess.run(
                [sys.executable, "-m", "liverplan.cli", "plan", str(case_dir), "--out", f"{folder}/out", "--quiet",
                 "--power", "0.99", "--pi=" + ",".join(map(str, p_internal)), "--pe=" + ",".join(map(str, p_external))],
                check=True, env=dict(os.environ, PYTHONPATH=str(ROOT / "LiverResectionPlanning")),
            )
    return run


def _cold_caches():
    """Forget the cached closed surfaces, label images and voxelised tumours (nothing reused)."""
    distance._closed_surfaces.clear()
    labelmaps._labelmaps.clear()
    labelmaps._voxelised.clear()


def stages():
    result = []
    demo = phantom.ellipsoid_case(tumours=(((50.0, -15.0, 10.0), 12.0),))
    demo_plan = plan_resection(demo, placement="paper")
    normal = demo_plan.surface.normals(np.array([0.5]), np.array([0.5]))[0]
    edited = demo_plan.with_control_point(1, 1, demo_plan.surface.control_points[1, 1] + 3.0 * normal)
    result += [
        ("plan.plan_resection demo phantom (1 mm, 200x200 mesh)", lambda: plan_resection(demo, placement="paper")),
        ("plan.reevaluate demo phantom after one control-point edit", lambda: edited.reevaluate(demo)),
    ]
    case_dir = _case_dir()
    if case_dir is not None:
        case = layouts.read_case(case_dir)
        p_internal, p_external = case_a_reference_points(case)
        plan = plan_resection(case, p_internal=p_internal, p_external=p_external, power=0.99)
        normal = plan.surface.normals(np.array([0.5]), np.array([0.5]))[0]
        moved = plan.surface.control_points[1, 1] + 3.0 * normal
        edited_a = plan.with_control_point(1, 1, moved)
        preview = DragPreview(plan, case)
        slicer_preview = DragPreview(plan, case, resolution=(60, 60))
        offsets = [3.0 * np.sin(k) * normal for k in range(1000)]
        frame = iter(range(10**9))

        def drag(target=preview):
            return target.move_control_point(1, 1, plan.surface.control_points[1, 1] + offsets[next(frame) % 1000])

        def old_frame(resolution=plan.parameters.mesh_resolution):
            surface = plan.surface.with_control_point(1, 1, moved)
            return margins.margin_map(surface.mesh(resolution), case.tumours)

        result += [
            ("plan.reevaluate liver-case-a after one control-point edit (cached case structures)",
             lambda: edited_a.reevaluate(case)),
            ("plan.reevaluate liver-case-a after one control-point edit, baseline (caches emptied)",
             lambda: _cold_caches() or edited_a.reevaluate(case)),
            ("preview.DragPreview.move_control_point liver-case-a (200x200 mesh + margin colours)", drag),
            ("preview baseline: edit + new 200x200 mesh + exact margin_map, liver-case-a", old_frame),
            ("preview.DragPreview.move_control_point liver-case-a (60x60, the scene's preview)",
             lambda: drag(slicer_preview)),
            ("preview baseline: edit + new 60x60 mesh + exact margin_map (the scene's preview before)",
             lambda: old_frame((60, 60))),
            ("preview of a reference-point move liver-case-a: refit (plan_resection, evaluate=False) + 60x60 colours",
             lambda: slicer_preview.set_surface(plan_resection(
                 case, p_internal=p_internal + offsets[next(frame) % 1000], p_external=p_external, power=0.99,
                 evaluate=False).surface)),
            ("preview.DragPreview build liver-case-a (distance fields, once per tumour)",
             lambda: preview_module._fields.clear() or DragPreview(plan, case)),
            ("plan.plan_resection liver-case-a (1 mm)",
             lambda: plan_resection(case, p_internal=p_internal, p_external=p_external, power=0.99)),
            ("liverplan plan liver-case-a, cold process, with report", _cold_command(case_dir, p_internal, p_external)),
        ]
    return result


if __name__ == "__main__":
    for name, function in stages():
        print(name)
        function()


def summary() -> list[str]:
    """Exact distance evaluations of the clip to the liver: per-vertex bands against one band."""
    case_dir = _case_dir()
    if case_dir is None:
        return []
    case = layouts.read_case(case_dir)
    p_internal, p_external = case_a_reference_points(case)
    plan = plan_resection(case, p_internal=p_internal, p_external=p_external, power=0.99)
    mesh = plan.surface_mesh
    points, triangles = geometry.points_of(mesh), geometry.triangles_of(mesh)
    solid = distance.closed_surface(case.liver, "the liver")
    longest = distance.longest_edge_of(points, triangles)
    exact = distance.exact_signed(solid.distance, points)
    counts = {}
    for per_vertex in (False, True):
        values = distance.signed_near(solid, points, longest, triangles, per_vertex_band=per_vertex)
        counts[per_vertex] = int(np.count_nonzero(values == exact))
    preview = DragPreview(plan, case)
    frame = preview.move_control_point(1, 1, plan.surface.control_points[1, 1])
    tumour = distance.closed_surface(case.tumours[0], "tumour 1")
    mapped = numpy_support.vtk_to_numpy(mesh.GetPointData().GetArray(margins.DISTANCE_ARRAY))
    exact_map = distance.exact_signed(tumour.distance, points)
    exact_in_map = int(np.count_nonzero(mapped == exact_map))
    within = exact_map < plan.parameters.margin_threshold_mm + margins.MAP_EXACT_BEYOND_THRESHOLD_MM
    worst = float(np.abs(mapped - exact_map)[within].max())
    return [
        f"margin map of the plan, liver-case-a: exact distances at {exact_in_map} of {len(points)} vertices "
        f"(the others in their exact risk class, within {worst:.2f} mm up to the reach)",
        f"clip to the liver, liver-case-a surface mesh with skirt ({len(points)} vertices, longest edge "
        f"{longest:.1f} mm): exact distances at {counts[False]} vertices with one band, {counts[True]} with "
        "per-vertex bands",
        f"preview frame, liver-case-a: {frame.exact_evaluations} exact evaluations of {len(frame.distance_mm)} vertices; "
        f"distance field {' x '.join(map(str, preview._fields[0].shape))} nodes at {preview._fields[0].spacing_mm:.3f} mm",
    ]
