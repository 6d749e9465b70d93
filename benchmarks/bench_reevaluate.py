"""Re-evaluation after a drag (issue 14, items 4 and 7): today's code beside its baseline.

The baseline is ``liverplan.distance`` and ``liverplan.margins`` as of BASELINE_COMMIT
(before the per-cell bounds), read from git and imported under other names, with
``plan._evaluate`` of that commit re-stated in :func:`baseline_evaluate`; the mesh and
volumetry are today's in both (volumetry is another branch's work), so the two differ only
in the clip to the liver, the margins, the margin map and the vessel contacts. Both run in
the same process on the same edited plan with warm caches (the closed surfaces of the case,
its labelmap), as a drag re-evaluates.

Scaling (``summary()``): the same plan re-evaluated on liver-case-a's liver decimated to
10k triangles and then linearly subdivided to 40k, 160k and 640k (the same surface, more
triangles), tumours and vessels unchanged; the exponent k of time ~ n^k is the slope of a
least-squares line through (log n, log median time). Needs LIVERPLAN_DATA and git.
"""

from __future__ import annotations

import importlib.util
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import vtk

from liverplan import distance, io, plan_resection, volumetry
from liverplan import plan as plan_module

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_plan import _case_dir, case_a_reference_points  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
BASELINE_COMMIT = "d007f09"
SCALING_TRIANGLES = (10_000, 40_000, 160_000, 640_000)
SCALING_REPEAT = 3


def _module_from_git(name: str, replacements: dict[str, str]):
    text = subprocess.run(
        ["git", "show", f"{BASELINE_COMMIT}:LiverResectionPlanning/liverplan/{name}.py"],
        cwd=ROOT, check=True, capture_output=True, text=True,
    ).stdout
    for old, new in replacements.items():
        text = text.replace(old, new)
    with tempfile.NamedTemporaryFile("w", suffix=".py", delete=False) as handle:
        handle.write(text)
    spec = importlib.util.spec_from_file_location(f"liverplan._{name}_baseline", handle.name)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    Path(handle.name).unlink()
    return module


_baseline = {}


def baseline_margins():
    """``liverplan.margins`` of BASELINE_COMMIT, on the ``liverplan.distance`` of that commit."""
    if not _baseline:
        _baseline["distance"] = _module_from_git("distance", {})
        _baseline["margins"] = _module_from_git("margins", {"from .distance import": "from ._distance_baseline import"})
    return _baseline["margins"]


def baseline_evaluate(plan, case) -> dict:
    """``plan._evaluate`` of BASELINE_COMMIT (mesh, volumetry, clip, margins, map, contacts)."""
    margins = baseline_margins()
    parameters = plan.parameters
    timings = {}

    def run(name, function, *args, **kwargs):
        start = time.perf_counter()
        result = function(*args, **kwargs)
        timings[name] = time.perf_counter() - start
        return result

    sphere = plan_module._extension_sphere(plan.p_internal, plan.p_external, parameters)
    mesh = run("mesh", plan_module._surface_mesh, plan.surface, parameters, sphere, plan.p_internal, plan.contour_points)
    label = run("labelmap", volumetry.case_labelmap, case, parameters.spacing_mm)
    volumes = run("volumetry", volumetry.resection_volumes, label, mesh, tumours=case.tumours)
    inside = run("clip to liver", margins.in_liver_part, mesh, case.liver)
    found = run("margins", margins.safety_margins, inside, case.tumours, threshold_mm=parameters.margin_threshold_mm)
    mapped = run(
        "margin map", margins.margin_map, mesh, case.tumours, threshold_mm=parameters.margin_threshold_mm,
        exact_within_mm=parameters.margin_threshold_mm + margins.MAP_EXACT_BEYOND_THRESHOLD_MM,
    )
    contacts = run("vessel contacts", margins.vessel_contacts, inside, case.vessels)
    return {"volumetry": volumes, "margins": found, "vessel_contacts": contacts, "surface_mesh": mapped,
            "timings": timings}


def edited_plan(case):
    """The liver-case-a plan of bench_plan.py with control point (1, 1) moved 3 mm along the normal."""
    p_internal, p_external = case_a_reference_points(case)
    plan = plan_resection(case, p_internal=p_internal, p_external=p_external, power=0.99)
    normal = plan.surface.normals(np.array([0.5]), np.array([0.5]))[0]
    return plan.with_control_point(1, 1, plan.surface.control_points[1, 1] + 3.0 * normal)


def stages():
    case_dir = _case_dir()
    if case_dir is None:
        return []
    case = io.read_case(case_dir)
    edited = edited_plan(case)
    baseline_margins()
    return [
        ("plan.reevaluate liver-case-a after one control-point edit (warm caches)", lambda: edited.reevaluate(case)),
        (f"plan.reevaluate liver-case-a, baseline: distance + margins of {BASELINE_COMMIT} (warm caches)",
         lambda: baseline_evaluate(edited, case)),
    ]


def scaled_livers(liver: vtk.vtkPolyData) -> list[vtk.vtkPolyData]:
    """The liver decimated to SCALING_TRIANGLES[0] triangles, then subdivided (x4 each)."""
    decimate = vtk.vtkQuadricDecimation()
    decimate.SetInputData(liver)
    decimate.SetTargetReduction(1.0 - SCALING_TRIANGLES[0] / liver.GetNumberOfPolys())
    decimate.Update()
    meshes = [decimate.GetOutput()]
    while len(meshes) < len(SCALING_TRIANGLES):
        subdivide = vtk.vtkLinearSubdivisionFilter()
        subdivide.SetInputData(meshes[-1])
        subdivide.SetNumberOfSubdivisions(1)
        subdivide.Update()
        meshes.append(subdivide.GetOutput())
    return meshes


def _median_ms(function, repeat: int) -> float:
    function()  # warm-up: builds the case's structures once
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        function()
        times.append(1000.0 * (time.perf_counter() - start))
    return statistics.median(times)


def _exponent(counts, times) -> float:
    return float(np.polyfit(np.log(counts), np.log(times), 1)[0])


def summary() -> list[str]:
    case_dir = _case_dir()
    if case_dir is None:
        return []
    case = io.read_case(case_dir)
    edited = edited_plan(case)
    lines = []
    # Per-stage times of one re-evaluation each (after the rows' warm-up).
    new = edited.reevaluate(case)
    old = baseline_evaluate(edited, case)
    stages_ms = "; ".join(
        f"{name} {1000 * new.timings.get(name, 0):.0f} / {1000 * seconds:.0f}" for name, seconds in old["timings"].items()
    )
    lines.append(f"per stage, today / baseline (ms, one run): {stages_ms}")
    counts, today, before = [], [], []
    for liver in scaled_livers(case.liver):
        scaled = replace(case, liver=liver)
        counts.append(liver.GetNumberOfPolys())
        today.append(_median_ms(lambda scaled=scaled: edited.reevaluate(scaled), SCALING_REPEAT))
        before.append(_median_ms(lambda scaled=scaled: baseline_evaluate(edited, scaled), SCALING_REPEAT))
        distance._closed_surfaces.clear()  # one large liver at a time in memory
        volumetry._labelmaps.clear()
    lines.append(f"re-evaluation vs liver triangles (median of {SCALING_REPEAT}, ms): " + "; ".join(
        f"{n:,}: {t:.0f} (baseline {b:.0f})" for n, t, b in zip(counts, today, before)
    ))
    lines.append(f"exponent k of time ~ n^k over {counts[0]:,}-{counts[-1]:,} triangles: "
                 f"{_exponent(counts, today):.2f} (baseline {_exponent(counts, before):.2f})")
    return lines


if __name__ == "__main__":
    for line in summary():
        print(line)
