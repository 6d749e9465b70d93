"""Filling on real contours: fill_contour and contour -> surface mesh, against previous paths.

24 spherical cuts of liver-case-a (centres, radii and directions drawn around the paper's
initial sphere with a fixed seed, each cut EFA-smoothed to 100 points), each filled in the
sphere's chart and in the plane chart: 48 fills, nearly all of them folding as a Coons
patch (non-convex charts) and untangled. The baselines are the whole ``liverplan``
package as of ``BASELINE_COMMIT`` (before the direct coarse Winslow solve: multilevel
Gauss-Seidel sweeps, convergence stops, vectorised repair) and of ``ORIGINAL_COMMIT``
(sweeps to the limit, three-operand einsum refinement, per-vertex Nelder-Mead repair),
read from git into a temporary folder and imported under another name, so every path
runs in the same process on the same contours. Needs LIVERPLAN_DATA and git.

``stages()`` times all 48 fills per call; ``summary()`` (printed by run.py) gives the
median and worst single fill of every path (wall and CPU time), timed one contour at a
time with the paths taking turns on each contour, how far the
current grids lie from the baseline's, and the plan of the real-case command-line test's
sphere made with the current and with the baseline package (resected volume, margin).
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "LiverResectionPlanning"))
sys.path.insert(0, str(ROOT / "benchmarks"))

from baselines import package_at  # noqa: E402

from liverplan import contour, efa, filling, layouts  # noqa: E402
from liverplan.errors import LiverPlanError  # noqa: E402

BASELINE_COMMIT = "d007f09"
ORIGINAL_COMMIT = "831ea8f"
CONTOURS = 24
SEED = 1
GRID = (50, 50)
RESOLUTION = (200, 200)


def _case_dir() -> Path | None:
    folder = Path(os.environ.get("LIVERPLAN_DATA", ROOT.parent / "shared" / "data"))
    case_dir = folder / "liver-case-a"
    return case_dir if (case_dir / "liver.vtk").is_file() else None


class FillPath:
    """One filling path: a ``filling`` and a ``surface`` module of some version of liverplan."""

    def __init__(self, label: str, package):
        self.label = label
        self.filling = package.filling  # lp.filling in every layout compared
        self.surface = package.surface

    def fill(self, points, conform):
        sphere = None if conform is None else self.filling.Sphere(conform.center, conform.radius)
        return self.filling.fill_contour(points, shape=GRID, conform=sphere)

    def mesh(self, points, conform):
        return self.surface.fit_bezier(self.fill(points, conform)).mesh(RESOLUTION)


def real_contours(case) -> list[tuple[np.ndarray, filling.Sphere | None]]:
    """(contour, conform) pairs: CONTOURS spherical cuts of the liver, two charts each."""
    p_internal, p_external = contour.initial_reference_points(case.liver, case.tumours)
    direction = (p_internal - p_external) / np.linalg.norm(p_internal - p_external)
    radius = float(np.linalg.norm(p_internal - p_external))
    rng = np.random.default_rng(SEED)
    found = []
    while len(found) < 2 * CONTOURS:
        tilted = direction + 0.6 * rng.normal(size=3)
        tilted /= np.linalg.norm(tilted)
        r = radius * rng.uniform(0.6, 1.5)
        centre = p_internal + 15.0 * rng.normal(size=3)
        external = centre - r * tilted
        try:
            loop = contour.spherical_contour(case.liver, centre, external)
        except LiverPlanError:
            continue
        smooth = efa.smooth_contour(loop.points, n_points=100)
        found += [(smooth, filling.Sphere(tuple(external), r)), (smooth, None)]
    return found


_STATE = {}


def _setup():
    if "items" not in _STATE:
        case_dir = _case_dir()
        if case_dir is None:
            return None
        _STATE["items"] = real_contours(layouts.read_case(case_dir))
        _STATE["paths"] = [
            FillPath("current", sys.modules["liverplan"]),
            FillPath(f"baseline {BASELINE_COMMIT}", package_at(BASELINE_COMMIT)),
            FillPath(f"original {ORIGINAL_COMMIT}", package_at(ORIGINAL_COMMIT)),
        ]
    return _STATE["items"], _STATE["paths"]


def stages():
    state = _setup()
    if state is None:
        return []
    items, paths = state
    result = []
    for what, method in (("fill_contour 50x50", "fill"), ("contour -> 200x200 mesh", "mesh")):
        for path in paths:
            function = getattr(path, method)
            result.append(
                (
                    f"filling: {what}, all {len(items)} real contours, {path.label}",
                    lambda function=function: [function(p, c) for p, c in items],
                )
            )
    return result


def _per_contour(items, functions, repeat: int) -> tuple[np.ndarray, np.ndarray]:
    """Wall and CPU times (ms), (paths, contours): each the median of ``repeat`` runs of one contour.

    The paths take turns on every contour (each run of a contour runs every path once), so
    a change of the machine's load falls on all of them alike.
    """
    wall = np.zeros((len(functions), len(items), repeat))
    cpu = np.zeros_like(wall)
    for k, (points, conform) in enumerate(items):
        for run in range(repeat):
            for index, function in enumerate(functions):
                start, start_cpu = time.perf_counter(), time.process_time()
                function(points, conform)
                wall[index, k, run] = (time.perf_counter() - start) * 1000.0
                cpu[index, k, run] = (time.process_time() - start_cpu) * 1000.0
    return np.median(wall, axis=2), np.median(cpu, axis=2)


def grid_differences(items, current: FillPath, baseline: FillPath) -> np.ndarray:
    """Largest distance (mm) between the current and the baseline grid point of each contour."""
    return np.array(
        [
            float(np.linalg.norm(current.fill(p, c).points - baseline.fill(p, c).points, axis=-1).max())
            for p, c in items
        ]
    )


def reference_plan(package) -> str:
    """Resected volume and margin of the real-case command-line test's sphere, planned by ``package``.

    The sphere of ``Testing/core/test_cli.py``: the external point 60 mm from the tumour's
    centre along the paper's direction, the radius holding the tumour with a 10 mm margin,
    EFA power 0.99. A leak is reported as such (the plan refuses to give a volume).
    """
    # the package's own names (lp.read_case, lp.contour, ...) exist in every layout compared
    case = package.read_case(_case_dir())
    p_internal, p_external = package.contour.initial_reference_points(case.liver, case.tumours)
    centre = package.geometry.centre_of_mass(case.tumours[0])
    direction = (p_external - centre) / np.linalg.norm(p_external - centre)
    p_external = centre + 60.0 * direction
    radius = np.linalg.norm(package.geometry.points_of(case.tumours[0]) - p_external, axis=1).max() + 10.0
    p_internal = p_external - radius * direction
    try:
        plan = package.plan_resection(case, p_internal=p_internal, p_external=p_external, power=0.99)
    except package.LiverPlanError as error:
        return f"no plan: {error}"
    margin = min(m.min_mm for m in plan.margins)
    return (
        f"resected {plan.volumes['resected_ml']:.3f} ml, remnant {plan.volumes['remnant_percent']:.3f} %, "
        f"smallest margin {margin:.3f} mm, Bezier fit rms {plan.surface.fit_rms_mm:.2f} mm"
    )


def summary(repeat: int = 3) -> list[str]:
    """Median and worst per-contour times of every path, their folded cells, grid differences."""
    state = _setup()
    if state is None:
        return ["filling: liver-case-a not found (set LIVERPLAN_DATA)"]
    items, paths = state
    lines = []
    for what, method in (("fill_contour 50x50", "fill"), ("contour -> 200x200 mesh", "mesh")):
        wall, cpu = _per_contour(items, [getattr(path, method) for path in paths], repeat)
        for index, path in enumerate(paths):
            ratio = (
                ""
                if index == 0
                else f"; median per-contour ratio to current {np.median(wall[index] / wall[0]):.1f}x wall, "
                f"{np.median(cpu[index] / cpu[0]):.1f}x CPU"
            )
            lines.append(
                f"filling: {what}, {len(items)} real contours, {path.label}: median "
                f"{np.median(wall[index]):.2f} ms wall ({np.median(cpu[index]):.2f} CPU), worst "
                f"{wall[index].max():.1f} ms wall ({cpu[index].max():.1f} CPU){ratio}"
            )
    for path in paths:
        grids = [path.fill(p, c) for p, c in items]
        lines.append(
            f"filling: {path.label}: {sum(g.untangled for g in grids)} of {len(items)} grids untangled, "
            f"{sum(g.folded_cells > 0 for g in grids)} left with folded cells"
        )
    difference = grid_differences(items, paths[0], paths[1])
    lines.append(
        f"filling: current vs {paths[1].label} grids, largest point distance per contour: median "
        f"{np.median(difference):.2f} mm, 90th percentile {np.percentile(difference, 90):.2f} mm, "
        f"worst {difference.max():.2f} mm"
    )
    for path, package in zip(paths[:2], (sys.modules["liverplan"], package_at(BASELINE_COMMIT))):
        lines.append(
            f"filling: liver-case-a plan of the test_cli sphere, {path.label}: {reference_plan(package)}"
        )
    return lines


if __name__ == "__main__":
    print("\n".join(summary()))
