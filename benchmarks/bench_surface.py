"""Filling and surface stages: contour -> 50 x 50 grid -> bicubic Bezier -> 200 x 200 mesh.

The liver-case-a rows also run the whole path of ``bench_filling.BASELINE_COMMIT`` (the
package read from git) on the same contour, and the fit and mesh once with BLAS left at
the thread count the environment gives (the library limits it to one thread around its
small-matrix products, ``liverplan.kernels.bspline.single_threaded_blas``).

Targets (issue 4): fill_contour 50 x 50 + fit_bezier + mesh(200, 200) under 5 ms; editing
one control point and re-meshing under 2 ms (timed both into a new mesh and into the
displayed one, ``mesh(into=...)``). geomdl evaluates the same surface at the
same 200 x 200 parameters in the same run, for the ratio. The smooth contour is a wavy
sphere-cap contour (its Coons patch does not fold); the liver-case-a contour (the paper's
initial sphere, EFA-smoothed to 100 points) folds and is untangled. Run directly
(``python benchmarks/bench_surface.py``) to print the geomdl ratio as well.
"""

from __future__ import annotations

import contextlib
import os
import sys
from pathlib import Path

import numpy as np
from geomdl import BSpline as GeomdlBSpline

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "LiverResectionPlanning"))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_filling import BASELINE_COMMIT, FillPath, package_at  # noqa: E402

from liverplan import bspline, contour, efa, layouts, surface  # noqa: E402
from liverplan.stages.filling import Sphere, fill_contour  # noqa: E402
from liverplan.stages.surface import fit_bezier, fit_bspline  # noqa: E402

RESOLUTION = (200, 200)
GRID = (50, 50)


def _case_dir() -> Path | None:
    folder = Path(os.environ.get("LIVERPLAN_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))
    case_dir = folder / "liver-case-a"
    return case_dir if (case_dir / "liver.vtk").is_file() else None


def smooth_contour() -> tuple[np.ndarray, Sphere]:
    """100 points on a 120 mm sphere, a cap of 35 degrees whose rim waves by 15 %."""
    center, radius = np.array([-60.0, -190.0, -280.0]), 120.0
    phi = np.linspace(0, 2 * np.pi, 100, endpoint=False)
    polar = np.radians(35) * (1 + 0.15 * np.cos(3 * phi))
    axis = np.array([0.6, 0.0, 0.8])
    e1 = np.array([0.0, 1.0, 0.0])
    e2 = np.cross(axis, e1)
    directions = np.cos(polar)[:, None] * axis + np.sin(polar)[:, None] * (
        np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2
    )
    return center + radius * directions, Sphere(tuple(center), radius)


def liver_contour() -> tuple[np.ndarray, Sphere] | None:
    case_dir = _case_dir()
    if case_dir is None:
        return None
    case = layouts.read_case(case_dir)
    p_internal, p_external = contour.initial_reference_points(case.liver, case.tumours)
    loop = contour.spherical_contour(case.liver, p_internal, p_external)
    radius = float(np.linalg.norm(p_internal - p_external))
    return efa.smooth_contour(loop.points, n_points=100), Sphere(tuple(p_external), radius)


def geomdl_twin(surface) -> GeomdlBSpline.Surface:
    """The same Bezier patch as a geomdl surface."""
    twin = GeomdlBSpline.Surface()
    twin.degree_u, twin.degree_v = surface.degree
    twin.ctrlpts_size_u, twin.ctrlpts_size_v = surface.control_points.shape[:2]
    twin.ctrlpts = surface.control_points.reshape(-1, 3).tolist()
    twin.knotvector_u, twin.knotvector_v = (k.tolist() for k in surface.knots)
    return twin


@contextlib.contextmanager
def blas_as_environment():
    """Run the enclosed calls without the library's one-thread BLAS limit (for the ratio)."""
    modules = (bspline, surface)
    saved = [module.single_threaded_blas for module in modules]
    for module in modules:
        module.single_threaded_blas = contextlib.nullcontext
    try:
        yield
    finally:
        for module, function in zip(modules, saved):
            module.single_threaded_blas = function


def _unlimited(function):
    def run():
        with blas_as_environment():
            return function()

    return run


def stages():
    points, sphere = smooth_contour()
    grid = fill_contour(points, shape=GRID, conform=sphere)
    assert not grid.untangled
    surface = fit_bezier(grid)
    moved = surface.control_points[1, 2] + np.array([2.0, -1.0, 3.0])
    u = np.linspace(0.0, 1.0, RESOLUTION[0])
    v = np.linspace(0.0, 1.0, RESOLUTION[1])
    displayed = surface.mesh(RESOLUTION)
    twin = geomdl_twin(surface)
    parameters = [(a, b) for a in u for b in v]
    np.testing.assert_allclose(
        np.array(twin.evaluate_list(parameters[:500])), surface.evaluate(u, v, grid=True).reshape(-1, 3)[:500]
    )

    result = [
        (
            "surface: fill_contour 50x50 + fit_bezier + mesh 200x200, smooth cap contour",
            lambda: fit_bezier(fill_contour(points, shape=GRID, conform=sphere)).mesh(RESOLUTION),
        ),
        (
            "surface: fill_contour 50x50, smooth cap contour",
            lambda: fill_contour(points, shape=GRID, conform=sphere),
        ),
        ("surface: fit_bezier bicubic to 50x50", lambda: fit_bezier(grid)),
        ("surface: fit_bspline 6x6 bicubic to 50x50", lambda: fit_bspline(grid)),
        ("surface: mesh 200x200 (points, normals, tcoords)", lambda: surface.mesh(RESOLUTION)),
        (
            "surface: edit one control point + mesh 200x200 (new mesh)",
            lambda: surface.with_control_point(1, 2, moved).mesh(RESOLUTION),
        ),
        (
            "surface: edit one control point + mesh 200x200 (into the displayed mesh)",
            lambda: surface.with_control_point(1, 2, moved).mesh(RESOLUTION, into=displayed),
        ),
        ("surface: evaluate 200x200, liverplan", lambda: surface.evaluate(u, v, grid=True)),
        ("surface: evaluate 200x200, geomdl", lambda: twin.evaluate_list(parameters)),
    ]
    liver = liver_contour()
    if liver is not None:
        liver_points, liver_sphere = liver
        liver_grid = fill_contour(liver_points, shape=GRID, conform=liver_sphere)
        label = "liver-case-a contour (untangled)" if liver_grid.untangled else "liver-case-a contour"
        result += [
            (
                f"surface: fill_contour 50x50 + fit_bezier + mesh 200x200, {label}",
                lambda: fit_bezier(fill_contour(liver_points, shape=GRID, conform=liver_sphere)).mesh(
                    RESOLUTION
                ),
            ),
            (
                f"surface: fill_contour 50x50, {label}",
                lambda: fill_contour(liver_points, shape=GRID, conform=liver_sphere),
            ),
            (
                "surface: fill_contour 50x50, liver-case-a contour, plane chart",
                lambda: fill_contour(liver_points, shape=GRID),
            ),
        ]
        baseline = FillPath(f"baseline {BASELINE_COMMIT}", package_at(BASELINE_COMMIT))
        result += [
            (
                f"surface: fill_contour 50x50 + fit_bezier + mesh 200x200, liver-case-a contour, "
                f"baseline {BASELINE_COMMIT}",
                lambda: baseline.mesh(liver_points, liver_sphere),
            ),
            (
                f"surface: fill_contour 50x50, liver-case-a contour, baseline {BASELINE_COMMIT}",
                lambda: baseline.fill(liver_points, liver_sphere),
            ),
            (
                "surface: fill_contour 50x50 + fit_bezier + mesh 200x200, liver-case-a contour, "
                "BLAS threads of the environment",
                _unlimited(
                    lambda: fit_bezier(fill_contour(liver_points, shape=GRID, conform=liver_sphere)).mesh(
                        RESOLUTION
                    )
                ),
            ),
        ]
    weights = 1.0 + 0.1 * np.random.default_rng(0).random((6, 6))  # not separable: the full system
    result += [
        (
            "surface: fit_bspline 6x6 NURBS, general weights, BLAS limited to one thread",
            lambda: fit_bspline(grid, weights=weights),
        ),
        (
            "surface: fit_bspline 6x6 NURBS, general weights, BLAS threads of the environment",
            _unlimited(lambda: fit_bspline(grid, weights=weights)),
        ),
        (
            "surface: fit_bezier + mesh 200x200, BLAS limited to one thread",
            lambda: fit_bezier(grid).mesh(RESOLUTION),
        ),
        (
            "surface: fit_bezier + mesh 200x200, BLAS threads of the environment",
            _unlimited(lambda: fit_bezier(grid).mesh(RESOLUTION)),
        ),
    ]
    return result


def main() -> int:
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from run import time_stage

    timings = {}
    for name, function in stages():
        median, best = time_stage(function, repeat=15)
        timings[name] = median
        print(f"{name:<78} {median:9.2f} ms  (min {best:.2f})")
    ours = timings["surface: evaluate 200x200, liverplan"]
    theirs = timings["surface: evaluate 200x200, geomdl"]
    print(f"geomdl / liverplan evaluation time, same surface and parameters: {theirs / ours:.0f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
