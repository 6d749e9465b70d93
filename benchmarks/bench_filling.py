"""Filling on real contours: fill_contour and contour -> surface mesh, against the previous path.

24 spherical cuts of liver-case-a (centres, radii and directions drawn around the paper's
initial sphere with a fixed seed, each cut EFA-smoothed to 100 points), each filled in the
sphere's chart and in the plane chart: 48 fills, nearly all of them folding as a Coons
patch (non-convex charts) and untangled. The baseline is ``liverplan/grids.py`` as of
``BASELINE_COMMIT`` (Winslow sweeps to the limit, three-operand einsum refinement,
per-vertex Nelder-Mead repair), read from git and imported under another name, so both
paths run in the same process on the same contours. Needs LIVERPLAN_DATA and git.

``stages()`` times all 48 fills per call; ``summary()`` (printed by run.py) gives the
median and worst single fill of both paths, timed one contour at a time.
"""

from __future__ import annotations

import importlib.util
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "LiverResectionPlanning"))

from liverplan import contour, efa, filling, grids, layouts  # noqa: E402
from liverplan.errors import LiverPlanError  # noqa: E402
from liverplan.stages.surface import fit_bezier  # noqa: E402

BASELINE_COMMIT = "831ea8f"
CONTOURS = 24
SEED = 1
GRID = (50, 50)
RESOLUTION = (200, 200)


def _case_dir() -> Path | None:
    folder = Path(os.environ.get("LIVERPLAN_DATA", ROOT.parent / "shared" / "data"))
    case_dir = folder / "liver-case-a"
    return case_dir if (case_dir / "liver.vtk").is_file() else None


def baseline_grids():
    """``liverplan.kernels.grids`` as of BASELINE_COMMIT, imported as ``liverplan._grids_baseline``."""
    text = subprocess.run(
        ["git", "show", f"{BASELINE_COMMIT}:LiverResectionPlanning/liverplan/grids.py"],
        cwd=ROOT,
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    with tempfile.NamedTemporaryFile("w", suffix=".py", delete=False) as handle:
        handle.write(text)
    spec = importlib.util.spec_from_file_location("liverplan._grids_baseline", handle.name)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    os.unlink(handle.name)
    return module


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


def _with_grids(module, function):
    """Run function() with liverplan.stages.filling using the given grids module."""
    saved = filling.grids
    filling.grids = module
    try:
        return function()
    finally:
        filling.grids = saved


def _fill_all(items, module):
    return _with_grids(module, lambda: [filling.fill_contour(p, shape=GRID, conform=c) for p, c in items])


def _mesh_all(items, module):
    return _with_grids(
        module,
        lambda: [
            fit_bezier(filling.fill_contour(p, shape=GRID, conform=c)).mesh(RESOLUTION) for p, c in items
        ],
    )


_STATE = {}


def _setup():
    if "items" not in _STATE:
        case_dir = _case_dir()
        if case_dir is None:
            return None
        _STATE["items"] = real_contours(layouts.read_case(case_dir))
        _STATE["baseline"] = baseline_grids()
    return _STATE["items"], _STATE["baseline"]


def stages():
    state = _setup()
    if state is None:
        return []
    items, baseline = state
    return [
        (
            f"filling: fill_contour 50x50, all {len(items)} real contours, current",
            lambda: _fill_all(items, grids),
        ),
        (
            f"filling: fill_contour 50x50, all {len(items)} real contours, baseline",
            lambda: _fill_all(items, baseline),
        ),
        (
            f"filling: contour -> 200x200 mesh, all {len(items)} real contours, current",
            lambda: _mesh_all(items, grids),
        ),
        (
            f"filling: contour -> 200x200 mesh, all {len(items)} real contours, baseline",
            lambda: _mesh_all(items, baseline),
        ),
    ]


def _per_contour(items, module, function, repeat: int) -> list[float]:
    """Median over ``repeat`` runs of each contour's time (ms), one contour at a time."""
    times = []
    for points, conform in items:
        runs = []
        for _ in range(repeat):
            start = time.perf_counter()
            _with_grids(module, lambda p=points, c=conform: function(p, c))
            runs.append((time.perf_counter() - start) * 1000.0)
        times.append(statistics.median(runs))
    return times


def summary(repeat: int = 3) -> list[str]:
    """Median and worst per-contour times of both paths, and their folded cells."""
    state = _setup()
    if state is None:
        return ["filling: liver-case-a not found (set LIVERPLAN_DATA)"]
    items, baseline = state

    def fill(p, c):
        return filling.fill_contour(p, shape=GRID, conform=c)

    def mesh(p, c):
        return fit_bezier(filling.fill_contour(p, shape=GRID, conform=c)).mesh(RESOLUTION)

    lines = []
    folds = {}
    for label, module in (("current", grids), ("baseline", baseline)):
        results = _with_grids(module, lambda: [fill(p, c) for p, c in items])
        folds[label] = (sum(g.folded_cells > 0 for g in results), sum(g.untangled for g in results))
    for what, function in (("fill_contour 50x50", fill), ("contour -> 200x200 mesh", mesh)):
        current = _per_contour(items, grids, function, repeat)
        old = _per_contour(items, baseline, function, repeat)
        ratio = np.median(np.array(old) / np.array(current))
        lines.append(
            f"filling: {what}, {len(items)} real contours: median {statistics.median(current):.1f} ms, "
            f"worst {max(current):.1f} ms; baseline median {statistics.median(old):.1f} ms, worst {max(old):.1f} ms; "
            f"median per-contour speed-up {ratio:.1f}x"
        )
    for label, (folded, untangled) in folds.items():
        lines.append(
            f"filling: {label}: {untangled} of {len(items)} grids untangled, {folded} left with folded cells"
        )
    return lines


if __name__ == "__main__":
    print("\n".join(summary()))
