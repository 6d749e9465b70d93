"""Volumetry of a plan with several resections against one resection on the same image.

The 512 x 512 x 300 label image at 0.8 mm of bench_volumetry (an ellipsoid liver of about
1.79 l) with five tumours of 8 mm radius near its surface (along +x, -x, +y, -y, +z), each
cut off by its own 200 x 200 plane mesh (neighbouring planes overlap inside the liver).
Timed: the one-surface ``resection_volumes`` (grown from the first tumour),
``multi_resection_volumes`` with that one surface, and with all five, each beside the
baseline (the volumetry of bench_volumetry.BASELINE_COMMIT, same process, checked voxel
for voxel). Target (issue 12): five resections at most 1.5x the time of one.
``python benchmarks/bench_resections.py`` prints the ratios.
"""

from __future__ import annotations

import logging
import sys
import time
from pathlib import Path

import numpy as np
import SimpleITK as sitk

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "LiverResectionPlanning"))

from bench_volumetry import BASELINE_COMMIT, SEMI_AXES, SIZE, SPACING, baseline_volumetry, plane_patch  # noqa: E402

from liverplan import labelmaps, multivolumetry, volumetry  # noqa: E402

DIRECTIONS = np.array([(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1)], dtype=np.float64)
TUMOUR_RADIUS = 8.0


def _tumour_centres() -> np.ndarray:
    return 0.75 * DIRECTIONS * SEMI_AXES


def _label_image() -> sitk.Image:
    """The benchmark liver with tumour i (label 2 + i) at 3/4 of the semi-axis along direction i."""
    nx, ny, nz = SIZE
    centre = np.array(SIZE) * SPACING / 2.0
    x = np.arange(nx) * SPACING - centre[0]
    y = np.arange(ny) * SPACING - centre[1]
    array = np.zeros(SIZE[::-1], dtype=np.uint8)
    tumours = _tumour_centres()
    for k in range(nz):
        z = k * SPACING - centre[2]
        if abs(z) > SEMI_AXES[2]:
            continue
        liver = (x[None, :] / SEMI_AXES[0]) ** 2 + (y[:, None] / SEMI_AXES[1]) ** 2 + (z / SEMI_AXES[2]) ** 2 <= 1
        array[k] = liver
        for number, (a, b, c) in enumerate(tumours):
            inside = (x[None, :] - a) ** 2 + (y[:, None] - b) ** 2 + (z - c) ** 2 <= TUMOUR_RADIUS**2
            array[k][inside & liver] = 2 + number
    image = sitk.GetImageFromArray(array)
    image.SetSpacing((SPACING,) * 3)
    image.SetOrigin(tuple(-centre))
    return image


def _planes() -> list:
    """Plane i, perpendicular to direction i, 8 mm outside tumour i (wound towards the remnant)."""
    centres = _tumour_centres()
    return [
        plane_patch(d * (np.linalg.norm(c) - TUMOUR_RADIUS - 8.0), -d, 130.0, 200)
        for d, c in zip(DIRECTIONS, centres)
    ]


def _scan_all(image, planes):
    """The scan conversion of the five planes alone, as multi_resection_volumes does it (on
    the liver's box, the triangles near the liver only)."""
    from liverplan.kernels.barrier import as_triangle_mesh, occupied_blocks, surface_crossings, to_index

    array = sitk.GetArrayViewFromImage(image)
    box = labelmaps._liver_box(array, 1)
    crop = np.array(array[box])
    offset = np.array([b.start for b in box[::-1]])
    size = np.array(crop.shape[::-1])
    meshes = [as_triangle_mesh(plane) for plane in planes]

    def scan():
        occupied = occupied_blocks(crop, 1)
        for points, triangles in meshes:
            index = to_index(image, points) - offset
            surface_crossings(index, triangles, size, occupied=occupied)

    return scan


def stages():
    image = _label_image()
    planes = _planes()
    seed = [tuple(_tumour_centres()[0])]
    baseline = baseline_volumetry()
    five = [[i] for i in range(5)]
    return [
        ("resections: resection_volumes 512x512x300, 1 plane", lambda: volumetry.resection_volumes(image, planes[0], seeds=seed)),
        ("resections: multi_resection_volumes, 1 plane", lambda: multivolumetry.multi_resection_volumes(image, planes[:1], targets=[[0]])),
        ("resections: multi_resection_volumes, 5 planes", lambda: multivolumetry.multi_resection_volumes(image, planes, targets=five)),
        ("resections: scan conversion of the 5 planes alone", _scan_all(image, planes)),
        (
            f"resections: baseline ({BASELINE_COMMIT}) resection_volumes, 1 plane",
            lambda: baseline.resection_volumes(image, planes[0], seeds=seed),
        ),
        (
            f"resections: baseline ({BASELINE_COMMIT}) multi_resection_volumes, 1 plane",
            lambda: baseline.multi_resection_volumes(image, planes[:1], targets=[[0]]),
        ),
        (
            f"resections: baseline ({BASELINE_COMMIT}) multi_resection_volumes, 5 planes",
            lambda: baseline.multi_resection_volumes(image, planes, targets=five),
        ),
    ]


def _same(result, baseline) -> bool:
    return (
        np.array_equal(result.membership, baseline.membership)
        and result.resection_voxels == baseline.resection_voxels
        and result.findings == baseline.findings
        and (result.resected_voxels, result.barrier_voxels) == (baseline.resected_voxels, baseline.barrier_voxels)
    )


def main(repeat: int = 7) -> None:
    """Median of ``repeat`` runs of each stage, the stages interleaved in every round (the
    machine's load then weighs on each alike: the ratios are the numbers to read), as
    wall time and as this process's CPU time (all its threads: less sensitive to the
    other processes on a shared machine)."""
    logging.disable(logging.WARNING)  # the findings of the partial plans, once per run
    named = stages()
    result = named[2][1]()
    print(f"overlap {result.overlap_ml:.1f} ml, findings {list(result.findings)}")
    print(
        "same voxels as the baseline (memberships, counts, findings): 1 plane "
        f"{_same(named[1][1](), named[5][1]())}, 5 planes {_same(result, named[6][1]())}"
    )
    for _, function in named:
        function()
    times = [[] for _ in named]
    cpu = [[] for _ in named]
    for _ in range(repeat):
        for row, cpu_row, (_, function) in zip(times, cpu, named):
            start, start_cpu = time.perf_counter(), time.process_time()
            function()
            row.append(time.perf_counter() - start)
            cpu_row.append(time.process_time() - start_cpu)
    for label, columns in (("wall", times), ("CPU", cpu)):
        rows = [(name, float(np.median(row))) for (name, _), row in zip(named, columns)]
        print(f"--- {label} time, median of {repeat}")
        for name, seconds in rows:
            print(f"{name:<55} {1000 * seconds:9.1f} ms")
        print(f"5 resections / 1 (resection_volumes): {rows[2][1] / rows[0][1]:.2f}x (target at most 1.5x)")
        print(f"5 resections / 1 (multi_resection_volumes): {rows[2][1] / rows[1][1]:.2f}x")
        print(f"scan conversion of the 5 planes: {rows[3][1] / rows[2][1]:.0%} of the 5-resection time")
        print(
            f"baseline: 5 resections / 1 (resection_volumes) {rows[6][1] / rows[4][1]:.2f}x, "
            f"/ 1 (multi_resection_volumes) {rows[6][1] / rows[5][1]:.2f}x; "
            f"today / baseline: 1 plane {rows[0][1] / rows[4][1]:.2f}x, multi 1 plane {rows[1][1] / rows[5][1]:.2f}x, "
            f"5 planes {rows[2][1] / rows[6][1]:.2f}x"
        )


if __name__ == "__main__":
    main()
