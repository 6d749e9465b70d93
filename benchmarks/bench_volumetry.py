"""Volumetry and margins against their bare library baselines, measured in the same run.

* Volumetry on a 512 x 512 x 300 label image at 0.8 mm (an ellipsoid liver of about
  1.79 l with a 15 mm tumour) cut by an oblique 200 x 200 plane mesh, against a bare
  SimpleITK ConnectedThreshold from the tumour on the same image (target: at most 2x).
* Safety margins of a 200 x 200 surface against a 4k-triangle tumour (target: under
  30 ms), against vtkImplicitPolyDataDistance evaluating the same 40,000 points.

``python benchmarks/bench_volumetry.py`` measures the volumetry targets of issue 14 on
the same phantom resampled from 1e6 to 8e7 voxels (same liver, same plane): the fixed
cost (time above the bare growth at 1e6 voxels), the ratio to the bare SimpleITK
ConnectedThreshold on the same image at each size, the scaling exponent k of time ~
voxels^k, and the extra peak memory of a call (a fresh process per measurement). Each
is measured beside the baseline: the volumetry of commit BASELINE_COMMIT, read from git
and run in the same process, whose results are checked voxel for voxel against today's
(on the phantoms and on liver-case-a's automatic plan).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import SimpleITK as sitk
import vtk
from vtk.util import numpy_support

sys.path.insert(0, str(Path(__file__).resolve().parent))

from baselines import package_at  # noqa: E402

from liverplan import labelmaps, layouts, margins, phantom, volumetry  # noqa: E402
from liverplan.kernels.geometry import points_of, polydata_from_arrays  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
#: The volumetry before the work on issue 14 items 4, 5 and 7 (the baseline rows).
BASELINE_COMMIT = "d007f09"

SIZE = (512, 512, 300)
SPACING = 0.8
SEMI_AXES = np.array([95.0, 75.0, 60.0])
TUMOUR_CENTRE = np.array([35.0, -10.0, 5.0])
TUMOUR_RADIUS = 15.0


def baseline_volumetry():
    """``lp.volumetry`` (with its ``barrier``) as of BASELINE_COMMIT, the whole package read
    from git (:func:`baselines.package_at`): both versions run in the same process."""
    return package_at(BASELINE_COMMIT).volumetry


def _label_image(size=SIZE, spacing: float = SPACING) -> sitk.Image:
    """The 0.8 mm benchmark liver, centred in the image; filled slice by slice (small memory)."""
    nx, ny, nz = size
    centre = np.array(size) * spacing / 2.0
    x = np.arange(nx) * spacing - centre[0]
    y = np.arange(ny) * spacing - centre[1]
    array = np.zeros(tuple(size)[::-1], dtype=np.uint8)
    for k in range(nz):
        z = k * spacing - centre[2]
        if abs(z) > SEMI_AXES[2]:
            continue
        liver = (x[None, :] / SEMI_AXES[0]) ** 2 + (y[:, None] / SEMI_AXES[1]) ** 2 + (
            z / SEMI_AXES[2]
        ) ** 2 <= 1
        tumour = (x[None, :] - TUMOUR_CENTRE[0]) ** 2 + (y[:, None] - TUMOUR_CENTRE[1]) ** 2 + (
            z - TUMOUR_CENTRE[2]
        ) ** 2 <= TUMOUR_RADIUS**2
        array[k] = np.where(tumour & liver, 2, liver.astype(np.uint8))
    image = sitk.GetImageFromArray(array)
    image.SetSpacing((spacing,) * 3)
    image.SetOrigin(tuple(-centre))
    return image


def scaled_label_image(voxels: float) -> sitk.Image:
    """The benchmark image (same field of view, liver and tumour) with about ``voxels`` voxels."""
    spacing = SPACING * (np.prod(SIZE) / voxels) ** (1.0 / 3.0)
    size = tuple(int(round(n * SPACING / spacing)) for n in SIZE)
    return _label_image(size, spacing)


def cut_plane() -> vtk.vtkPolyData:
    """The oblique 200 x 200 plane mesh 8 mm from the tumour, normal towards the remnant."""
    normal = np.array([-1.0, 0.25, 0.15])
    normal /= np.linalg.norm(normal)
    return plane_patch(TUMOUR_CENTRE + (TUMOUR_RADIUS + 8.0) * normal, normal, 130.0, 200)


def plane_patch(point, normal, half_mm: float, resolution: int) -> vtk.vtkPolyData:
    """A square triangulated patch (resolution x resolution points), wound along ``normal``."""
    normal = np.asarray(normal, dtype=np.float64) / np.linalg.norm(normal)
    u = np.cross(normal, [0.0, 0.0, 1.0] if abs(normal[2]) < 0.9 else [1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    s = np.linspace(-half_mm, half_mm, resolution)
    grid = np.asarray(point) + s[:, None, None] * u + s[None, :, None] * v
    i, j = np.meshgrid(np.arange(resolution - 1), np.arange(resolution - 1), indexing="ij")
    a = (i * resolution + j).ravel()
    triangles = np.concatenate(
        [np.stack([a, a + 1, a + resolution + 1], 1), np.stack([a, a + resolution + 1, a + resolution], 1)]
    )
    return polydata_from_arrays(grid.reshape(-1, 3), triangles)


def stages():
    image = _label_image()
    seed_index = image.TransformPhysicalPointToIndex(tuple(TUMOUR_CENTRE))
    normal = np.array([-1.0, 0.25, 0.15])
    normal /= np.linalg.norm(normal)
    surface = cut_plane()
    small = scaled_label_image(1e6)
    small_seed = small.TransformPhysicalPointToIndex(tuple(TUMOUR_CENTRE))

    def bare_connected_threshold():
        return sitk.ConnectedThreshold(image, seedList=[seed_index], lower=1, upper=2)

    def resection_volumes():
        return volumetry.resection_volumes(image, surface)

    baseline = baseline_volumetry()

    # Margins: 200 x 200 surface, tumour of 4,092 triangles (66 meridians x 33 parallels).
    tumour = phantom.sphere_mesh(TUMOUR_CENTRE, TUMOUR_RADIUS, resolution=66)
    near_surface = plane_patch(TUMOUR_CENTRE + (TUMOUR_RADIUS + 5.0) * normal, normal, 100.0, 200)
    distance = vtk.vtkImplicitPolyDataDistance()
    distance.SetInput(tumour)
    query = numpy_support.numpy_to_vtk(points_of(near_surface), deep=True)

    def implicit_distance():
        values = vtk.vtkDoubleArray()
        distance.FunctionValue(query, values)
        return values

    def safety_margins():
        return margins.safety_margins(near_surface, [tumour], threshold_mm=10.0)

    def margin_map():
        return margins.margin_map(near_surface, [tumour])

    triangles = tumour.GetNumberOfPolys()
    result = [
        ("volumetry: bare sitk.ConnectedThreshold 512x512x300", bare_connected_threshold),
        ("volumetry: resection_volumes 512x512x300, 200x200 plane", resection_volumes),
        (
            f"volumetry: baseline ({BASELINE_COMMIT}) resection_volumes 512x512x300",
            lambda: baseline.resection_volumes(image, surface),
        ),
        (
            "volumetry: bare sitk.ConnectedThreshold, 1e6 voxels",
            lambda: sitk.ConnectedThreshold(small, seedList=[small_seed], lower=1, upper=2),
        ),
        ("volumetry: resection_volumes 1e6 voxels, 200x200 plane", lambda: volumetry.resection_volumes(small, surface)),
        (
            f"volumetry: baseline ({BASELINE_COMMIT}) resection_volumes 1e6 voxels",
            lambda: baseline.resection_volumes(small, surface),
        ),
        (f"margins: vtkImplicitPolyDataDistance 40k points vs {triangles} triangles", implicit_distance),
        (f"margins: safety_margins 200x200 vs {triangles} triangles", safety_margins),
        (f"margins: margin_map 200x200 vs {triangles} triangles", margin_map),
    ]
    case_dir = _case_dir()
    if case_dir is not None:
        case = layouts.read_case(case_dir)
        cut = plane_patch((2.0, -175.0, -303.0), (1.0, 0.0, 0.0), 160.0, 200)
        label = case.labelmap(1.0)
        result += [
            (
                "volumetry: resection_volumes liver-case-a 1 mm, 200x200 plane",
                lambda: volumetry.resection_volumes(label, cut, tumours=case.tumours),
            ),
            (
                f"volumetry: baseline ({BASELINE_COMMIT}) resection_volumes liver-case-a 1 mm",
                lambda: baseline.resection_volumes(label, cut, tumours=case.tumours),
            ),
            (
                "margins: safety_margins liver-case-a, 200x200 plane clipped to the liver",
                lambda: margins.safety_margins(cut, case.tumours, liver=case.liver),
            ),
            (
                "margins: vessel_contacts liver-case-a, 200x200 plane clipped to the liver",
                lambda: margins.vessel_contacts(cut, case.vessels, liver=case.liver),
            ),
        ]
    return result


def _case_dir() -> Path | None:
    folder = Path(os.environ.get("LIVERPLAN_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))
    case_dir = folder / "liver-case-a"
    return case_dir if (case_dir / "liver.vtk").is_file() else None


def _interleaved(functions, repeat: int, *, cpu: list | None = None) -> list[float]:
    """Median seconds of each function, the runs interleaved (the same load on each);
    ``cpu``: filled with the medians of this process's CPU time (all its threads)."""
    for function in functions:
        function()
    times = [[] for _ in functions]
    cpu_times = [[] for _ in functions]
    for _ in range(repeat):
        for row, cpu_row, function in zip(times, cpu_times, functions):
            start, start_cpu = time.perf_counter(), time.process_time()
            function()
            row.append(time.perf_counter() - start)
            cpu_row.append(time.process_time() - start_cpu)
    if cpu is not None:
        cpu[:] = [float(np.median(row)) for row in cpu_times]
    return [float(np.median(row)) for row in times]


def same_voxels(result, baseline) -> bool:
    """The two results agree voxel for voxel (masks) and in every count and warning."""
    return (
        (result.resected_voxels, result.remnant_voxels, result.total_voxels, result.barrier_voxels)
        == (baseline.resected_voxels, baseline.remnant_voxels, baseline.total_voxels, baseline.barrier_voxels)
        and tuple(result.warnings) == tuple(baseline.warnings)
        and np.array_equal(sitk.GetArrayViewFromImage(result.resected_mask), sitk.GetArrayViewFromImage(baseline.resected_mask))
        and np.array_equal(sitk.GetArrayViewFromImage(result.remnant_mask), sitk.GetArrayViewFromImage(baseline.remnant_mask))
    )


def scaling(sizes=(1e6, 3e6, 1e7, 3e7, 8e7), repeat: int = 7) -> None:
    """Volumetry against the bare growth and the baseline volumetry on the same image,
    from 1e6 to 8e7 voxels (runs interleaved)."""
    surface = cut_plane()
    baseline = baseline_volumetry()
    rows, cpu_rows = [], []
    for voxels in sizes:
        image = scaled_label_image(voxels)
        seed = image.TransformPhysicalPointToIndex(tuple(TUMOUR_CENTRE))
        same = same_voxels(volumetry.resection_volumes(image, surface), baseline.resection_volumes(image, surface))
        cpu = []
        ours, bare, before = _interleaved(
            [
                lambda image=image: volumetry.resection_volumes(image, surface),
                lambda image=image, seed=seed: sitk.ConnectedThreshold(image, seedList=[seed], lower=1, upper=2),
                lambda image=image: baseline.resection_volumes(image, surface),
            ],
            repeat if voxels < 5e7 else max(3, repeat // 2),
            cpu=cpu,
        )
        count = int(np.prod(image.GetSize()))
        rows.append((count, ours, bare, before))
        cpu_rows.append(cpu)
        print(
            f"{count:>11,} voxels {image.GetSize()}: resection_volumes {1000 * ours:8.1f} ms, bare "
            f"ConnectedThreshold {1000 * bare:8.1f} ms, ratio {ours / bare:5.2f}x, above it {1000 * (ours - bare):7.1f} ms; "
            f"baseline {1000 * before:8.1f} ms ({before / bare:5.2f}x bare); same voxels as the baseline: {same}; "
            f"CPU: {1000 * cpu[0]:.1f} / {1000 * cpu[1]:.1f} / {1000 * cpu[2]:.1f} ms ({cpu[0] / cpu[1]:.2f}x bare, "
            f"baseline {cpu[2] / cpu[1]:.2f}x)",
            flush=True,
        )
    counts, ours, bare, before = (np.array(column, dtype=float) for column in zip(*rows))
    k = np.polyfit(np.log(counts), np.log(ours), 1)[0]
    k_bare = np.polyfit(np.log(counts), np.log(bare), 1)[0]
    k_before = np.polyfit(np.log(counts), np.log(before), 1)[0]
    first = cpu_rows[0]
    print(
        f"fixed cost (above the bare growth at {int(counts[0]):,} voxels): {1000 * (ours[0] - bare[0]):.1f} ms wall, "
        f"{1000 * (first[0] - first[1]):.1f} ms CPU (target <= 10 ms); baseline {1000 * (before[0] - bare[0]):.1f} ms "
        f"wall, {1000 * (first[2] - first[1]):.1f} ms CPU"
    )
    print(
        f"scaling: resection_volumes ~ voxels^{k:.2f} (target k <= 1); bare ConnectedThreshold ~ voxels^{k_bare:.2f}; "
        f"baseline ~ voxels^{k_before:.2f}"
    )


def real_case(repeat: int = 7) -> None:
    """liver-case-a: the volumetry of the automatic plan's surface mesh (1 mm, with its
    skirt), through the shared case labelmap as plan_resection calls it, against the
    baseline on the same mesh and image; and the voxel-for-voxel check."""
    case_dir = _case_dir()
    if case_dir is None:
        print("liver-case-a not found (set LIVERPLAN_DATA): real-case check skipped")
        return
    import logging

    from liverplan.planning.planner import plan_resection

    logging.disable(logging.WARNING)
    baseline = baseline_volumetry()
    case = layouts.read_case(case_dir)
    plan = plan_resection(case)
    label = labelmaps.case_labelmap(case, plan.parameters.spacing_mm)
    mesh = plan.surface_mesh
    ours = volumetry.resection_volumes(label, mesh, tumours=case.tumours)
    before = baseline.resection_volumes(label, mesh, tumours=case.tumours)
    cpu = []
    new, old = _interleaved(
        [
            lambda: volumetry.resection_volumes(label, mesh, tumours=case.tumours),
            lambda: baseline.resection_volumes(label, mesh, tumours=case.tumours),
        ],
        repeat,
        cpu=cpu,
    )
    print(
        f"liver-case-a, automatic plan, {label.GetSize()} at {label.GetSpacing()[0]:.1f} mm, "
        f"{mesh.GetNumberOfPolys():,} triangles: resected {ours.resected_ml:.2f} ml of {ours.total_ml:.2f} ml "
        f"({ours.resected_voxels:,} voxels, {ours.barrier_voxels:,} barrier voxels); same voxels as the baseline: "
        f"{same_voxels(ours, before)}; resection_volumes {1000 * new:.1f} ms, baseline {1000 * old:.1f} ms "
        f"({old / new:.2f}x); CPU {1000 * cpu[0]:.1f} ms, baseline {1000 * cpu[1]:.1f} ms"
    )


def drag(repeat: int = 7, steps_mm=(0.0, 1.0, 2.0, 3.0, 2.0, 1.0, -1.0, -2.0)) -> None:
    """liver-case-a: the volumetry a drag re-evaluates. The plan of bench_reevaluate.py
    (the sphere of bench_plan.py) with control point (1, 1) moved along the surface normal
    by each of ``steps_mm`` in turn, each edit's surface mesh built as ``plan.reevaluate``
    builds it (with its skirt); every round times today's volumetry and the baseline's on
    each mesh in that order (a drag's sequence: today's reuses the previous growth's box),
    through the shared case labelmap, and checks the voxels."""
    case_dir = _case_dir()
    if case_dir is None:
        print("liver-case-a not found (set LIVERPLAN_DATA): drag skipped")
        return
    import logging

    from bench_reevaluate import edited_plan

    from liverplan import pipeline

    logging.disable(logging.WARNING)
    baseline = baseline_volumetry()
    case = layouts.read_case(case_dir)
    plan = edited_plan(case)
    normal = plan.surface.normals(np.array([0.5]), np.array([0.5]))[0]
    point = plan.surface.control_points[1, 1].copy()
    meshes = []
    for step in steps_mm:
        edited = plan.with_control_point(1, 1, point + step * normal)
        sphere = pipeline._extension_sphere(edited.p_internal, edited.p_external, edited.parameters)
        meshes.append(pipeline._surface_mesh(edited.surface, edited.parameters, sphere, edited.p_internal, edited.contour_points))
    label = labelmaps.case_labelmap(case, plan.parameters.spacing_mm)
    same = all(
        same_voxels(volumetry.resection_volumes(label, m, tumours=case.tumours), baseline.resection_volumes(label, m, tumours=case.tumours))
        for m in meshes
    )
    today, before, today_cpu, before_cpu = [], [], [], []
    counts = dict(labelmaps.growths)
    for _ in range(repeat):
        for mesh in meshes:
            for function, wall, cpu in (
                (volumetry.resection_volumes, today, today_cpu),
                (baseline.resection_volumes, before, before_cpu),
            ):
                start, start_cpu = time.perf_counter(), time.process_time()
                function(label, mesh, tumours=case.tumours)
                wall.append(time.perf_counter() - start)
                cpu.append(time.process_time() - start_cpu)
    hinted = labelmaps.growths["within the hint box"] - counts["within the hint box"]
    flooded = labelmaps.growths["flood fill"] - counts["flood fill"]
    result = volumetry.resection_volumes(label, meshes[-1], tumours=case.tumours)
    print(
        f"liver-case-a drag, {len(meshes)} edits of control point (1, 1) ({', '.join(f'{s:g}' for s in steps_mm)} mm), "
        f"{meshes[0].GetNumberOfPolys():,} triangles, last edit resected {result.resected_ml:.2f} ml; same voxels as the "
        f"baseline on every edit: {same}; resection_volumes median {1000 * np.median(today):.1f} ms wall, "
        f"{1000 * np.median(today_cpu):.1f} ms CPU; baseline {1000 * np.median(before):.1f} ms wall, "
        f"{1000 * np.median(before_cpu):.1f} ms CPU ({np.median(before) / np.median(today):.2f}x wall, "
        f"{np.median(before_cpu) / np.median(today_cpu):.2f}x CPU); today's growths: {hinted} within the last box, "
        f"{flooded} flood fills"
    )


_MEMORY_CHILD = """
import gc, sys
sys.path.insert(0, {benchmarks!r})
import numpy as np, SimpleITK as sitk
import bench_volumetry as bench
from liverplan import volumetry
mode, voxels = sys.argv[1], float(sys.argv[2])
if mode.startswith("baseline"):
    volumetry = bench.baseline_volumetry()
image = bench.scaled_label_image(voxels)
surface = bench.cut_plane()
seed = image.TransformPhysicalPointToIndex(tuple(bench.TUMOUR_CENTRE))
def call():
    if mode == "bare":
        return sitk.ConnectedThreshold(image, seedList=[seed], lower=1, upper=2)
    result = volumetry.resection_volumes(image, surface)
    if mode.endswith("masks"):
        result.resected_mask, result.remnant_mask
    return result
call()
gc.collect()
def status(key):
    for line in open("/proc/self/status"):
        if line.startswith(key):
            return int(line.split()[1]) * 1024
before = status("VmRSS")
with open("/proc/self/clear_refs", "w") as reset:
    reset.write("5")  # peak RSS := current RSS
kept = call()
print(status("VmHWM") - before, image.GetNumberOfPixels() * image.GetSizeOfPixelComponent())
"""


def memory(voxels: float = float(np.prod(SIZE))) -> None:
    """Extra peak RSS of one call (over the process's RSS just before it), in a fresh process."""
    code = _MEMORY_CHILD.format(benchmarks=str(Path(__file__).resolve().parent))
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1] / "LiverResectionPlanning"))
    for mode, what in (
        ("bare", "bare ConnectedThreshold (its output image)"),
        ("numbers", "resection_volumes, result kept, masks not read"),
        ("masks", "resection_volumes, both full-size masks read"),
        ("baseline", "baseline resection_volumes, result kept, masks not read"),
        ("baseline masks", "baseline resection_volumes, both full-size masks read"),
    ):
        output = subprocess.run(
            [sys.executable, "-c", code, mode, str(voxels)], capture_output=True, text=True, env=env, check=True
        ).stdout.split()
        extra, label = int(output[0]), int(output[1])
        print(f"extra peak memory, {what}: {extra / 2**20:7.1f} MiB = {extra / label:.2f}x the label image ({label / 2**20:.1f} MiB)")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeat", type=int, default=7)
    parser.add_argument("--no-memory", action="store_true")
    args = parser.parse_args(argv)
    import logging

    logging.disable(logging.WARNING)  # the phantom's warning, once per call
    scaling(repeat=args.repeat)
    real_case(repeat=args.repeat)
    drag(repeat=args.repeat)
    if not args.no_memory:
        memory()


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "LiverResectionPlanning"))
    main()
