"""Re-evaluation after a drag (issue 14, items 4 and 7): today's code beside its baseline.

The baseline is ``liverplan.kernels.distance`` and ``liverplan.stages.margins`` as of BASELINE_COMMIT
(before the per-cell bounds), read from git and imported under other names, with
``plan._evaluate`` of that commit re-stated in :func:`baseline_evaluate`; the mesh and
volumetry are today's in both (volumetry has its own benchmark), so the two differ only
in the clip to the liver, the margins, the margin map and the vessel contacts. Both run in
the same process on the same edited plan with warm caches (the closed surfaces of the case,
its labelmap), as a drag re-evaluates.

Scaling (``summary()``): the same plan re-evaluated on liver-case-a's liver decimated to
10k triangles and then linearly subdivided to 40k, 160k and 640k (the same surface, more
triangles), tumours and vessels unchanged; the exponent k of time ~ n^k is the slope of a
least-squares line through (log n, log median time). Needs LIVERPLAN_DATA and git.
"""

from __future__ import annotations

import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import vtk

from liverplan import distance, labelmaps, layouts, pipeline, plan_resection, volumetry

sys.path.insert(0, str(Path(__file__).resolve().parent))
from baselines import package_at  # noqa: E402
from bench_plan import _case_dir, case_a_reference_points  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
BASELINE_COMMIT = "d007f09"
SCALING_TRIANGLES = (10_000, 40_000, 160_000, 640_000)
SCALING_REPEAT = 3


def baseline_margins():
    """``lp.margins`` of BASELINE_COMMIT, on that commit's ``distance`` (the whole package
    read from git: :func:`baselines.package_at`)."""
    return package_at(BASELINE_COMMIT).margins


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

    sphere = pipeline._extension_sphere(plan.p_internal, plan.p_external, parameters)
    mesh = run("mesh", pipeline._surface_mesh, plan.surface, parameters, sphere, plan.p_internal, plan.contour_points)
    label = run("labelmap", labelmaps.case_labelmap, case, parameters.spacing_mm)
    volumes = run("volumetry", volumetry.resection_volumes, label, mesh, tumours=case.tumours)
    inside = run("clip to liver", margins.in_liver_part, mesh, case.liver)
    found = run("margins", margins.safety_margins, inside, case.tumours, threshold_mm=parameters.margin_threshold_mm)
    mapped = run(
        "margin map", margins.margin_map, mesh, case.tumours, threshold_mm=parameters.margin_threshold_mm,
        exact_within_mm=parameters.margin_threshold_mm + margins.MAP_EXACT_BEYOND_THRESHOLD_MM,
    )
    contacts = run("vessel contacts", margins.vessel_contacts, inside, case.vessels)
    return {"volumetry": volumes, "margins": found, "vessel_contacts": contacts, "surface_mesh": mapped,
            "timings": timings}  # fmt: skip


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
    case = layouts.read_case(case_dir)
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


def interleaved(today, baseline, repeat: int) -> tuple[list[float], list[float], list[dict], list[dict]]:
    """Wall times (ms) of ``today()`` and ``baseline()`` called in turn ``repeat`` times after
    one warm-up each (the machine's load then weighs on both alike), and their stage timings."""
    # Warm-up: builds the case's structures once (the bound grids at a surface's second
    # evaluation, as a drag's first re-evaluation does).
    today(), today(), baseline()
    times, before, stages_today, stages_before = [], [], [], []
    cpu.clear()
    for _ in range(repeat):
        start, start_cpu = time.perf_counter(), time.process_time()
        result = today()
        times.append(1000.0 * (time.perf_counter() - start))
        cpu.append(("today", 1000.0 * (time.process_time() - start_cpu)))
        stages_today.append(result.timings)
        start, start_cpu = time.perf_counter(), time.process_time()
        result = baseline()
        before.append(1000.0 * (time.perf_counter() - start))
        cpu.append(("baseline", 1000.0 * (time.process_time() - start_cpu)))
        stages_before.append(result["timings"])
    return times, before, stages_today, stages_before


#: (which, CPU ms) of the last interleaved() calls: the process's CPU time, threads included,
#: is less sensitive than wall time to other programs on a shared machine.
cpu: list[tuple[str, float]] = []


def serial_and_grids(edited, case, repeat: int) -> list[str]:
    """Today's re-evaluation with its stages one after the other (``pipeline.PARALLEL_STAGES``
    off) beside the parallel one, interleaved; and the one-off cost of the case's bound
    grids (built by the warm-up, ``ClosedSurface.grid``)."""
    def serial():
        pipeline.PARALLEL_STAGES = False
        try:
            return edited.reevaluate(case)
        finally:
            pipeline.PARALLEL_STAGES = True

    times, before, _, _ = interleaved(lambda: edited.reevaluate(case), lambda: _as_dict(serial()), repeat)
    cpu_parallel = statistics.median(ms for which, ms in cpu if which == "today")
    cpu_serial = statistics.median(ms for which, ms in cpu if which == "baseline")
    surfaces = [("liver", case.liver)] + [(f"tumour {k + 1}", t) for k, t in enumerate(case.tumours)]
    grids = [(name, distance.closed_surface(mesh, name).grid) for name, mesh in surfaces + list(case.vessels.items())]
    return [
        f"today with volumetry and the margin map in a worker thread / all stages on one thread (median of "
        f"{repeat}): {statistics.median(times):.0f} / {statistics.median(before):.0f} ms wall, "
        f"{cpu_parallel:.0f} / {cpu_serial:.0f} ms CPU",
        "bound grids, built once per case (ms, nodes, spacing mm): " + "; ".join(
            f"{name} {1000 * g.build_seconds:.0f} ({np.prod(g.shape) / 1e6:.1f}M, {g.spacing_mm:.2f})" for name, g in grids
        ),
    ]


def _as_dict(plan) -> dict:
    return {"timings": plan.timings}


def _exponent(counts, times) -> float:
    return float(np.polyfit(np.log(counts), np.log(times), 1)[0])


def summary(repeat: int = 7) -> list[str]:
    case_dir = _case_dir()
    if case_dir is None:
        return []
    case = layouts.read_case(case_dir)
    edited = edited_plan(case)
    times, before, stages_today, stages_before = interleaved(
        lambda: edited.reevaluate(case), lambda: baseline_evaluate(edited, case), repeat
    )
    median, median_before = statistics.median(times), statistics.median(before)
    lines = [
        f"plan.reevaluate liver-case-a, interleaved with the baseline (median of {repeat}): {median:.0f} ms "
        f"(min {min(times):.0f}) against {median_before:.0f} ms (min {min(before):.0f}): "
        f"{median_before / median:.1f}x",
    ]
    cpu_today = statistics.median(ms for which, ms in cpu if which == "today")
    cpu_before = statistics.median(ms for which, ms in cpu if which == "baseline")
    lines.append(f"CPU time, median: {cpu_today:.0f} ms against {cpu_before:.0f} ms: {cpu_before / cpu_today:.1f}x")
    parts = []
    for name in stages_before[0]:
        now = statistics.median(1000.0 * t.get(name, 0.0) for t in stages_today)
        then = statistics.median(1000.0 * t[name] for t in stages_before)
        parts.append(f"{name} {now:.0f} / {then:.0f}")
    lines.append("per stage, median ms today / baseline: " + "; ".join(parts))
    lines.extend(serial_and_grids(edited, case, repeat))
    counts, today, baseline = [], [], []
    for liver in scaled_livers(case.liver):
        scaled = replace(case, liver=liver)
        counts.append(liver.GetNumberOfPolys())
        now, then, _, _ = interleaved(
            lambda scaled=scaled: edited.reevaluate(scaled), lambda scaled=scaled: baseline_evaluate(edited, scaled),
            SCALING_REPEAT,
        )
        today.append(statistics.median(now))
        baseline.append(statistics.median(then))
        distance._closed_surfaces.clear()  # one large liver at a time in memory
        labelmaps._labelmaps.clear()
    lines.append(f"re-evaluation vs liver triangles (median of {SCALING_REPEAT}, ms): " + "; ".join(
        f"{n:,}: {t:.0f} (baseline {b:.0f})" for n, t, b in zip(counts, today, baseline)
    ))
    lines.append(f"exponent k of time ~ n^k over {counts[0]:,}-{counts[-1]:,} triangles: "
                 f"{_exponent(counts, today):.2f} (baseline {_exponent(counts, baseline):.2f})")
    return lines


if __name__ == "__main__":
    for line in summary():
        print(line)
