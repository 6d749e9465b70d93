"""Contour stages: exact sphere cut, band, closed curve, EFA fit and equidistant resampling.

Timed on the real liver of liver-case-a (20k triangles) and on a 200k-triangle ellipsoid
phantom. Run directly (``python benchmarks/bench_contour.py``) to print the reconstruction
accuracy of the smoothed contours as well.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "LiverResectionPlanning"))

from liverplan import contour, efa, layouts, phantom  # noqa: E402

# 448 meridians x 224 parallels: 198,912 triangles.
PHANTOM_RESOLUTION = 448


def _case_dir() -> Path | None:
    folder = Path(os.environ.get("LIVERPLAN_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))
    case_dir = folder / "liver-case-a"
    return case_dir if (case_dir / "liver.vtk").is_file() else None


def _phantom():
    liver = phantom.sphere_mesh((0, 0, 0), 1.0, resolution=PHANTOM_RESOLUTION, semi_axes=(90.0, 70.0, 60.0))
    tumour = phantom.sphere_mesh((30.0, -15.0, 10.0), 15.0, resolution=64)
    return liver, [tumour]


def _inputs():
    """(label, liver, tumours) of every benchmarked surface."""
    found = []
    case_dir = _case_dir()
    if case_dir is not None:
        case = layouts.read_case(case_dir)
        found.append(
            (f"liver-case-a ({case.liver.GetNumberOfPolys() // 1000}k triangles)", case.liver, case.tumours)
        )
    liver, tumours = _phantom()
    found.append((f"ellipsoid phantom ({liver.GetNumberOfPolys() // 1000}k triangles)", liver, tumours))
    return found


def _pipeline(liver, p_internal, p_external):
    loop = contour.spherical_contour(liver, p_internal, p_external)
    return efa.fit(loop.points).resample(100)


def stages():
    result = []
    for label, liver, tumours in _inputs():
        p_internal, p_external = contour.initial_reference_points(liver, tumours)
        points = contour.spherical_contour(liver, p_internal, p_external).points
        control = points[:: max(1, len(points) // 8)]
        result += [
            (
                f"contour cut + EFA fit + resample 100, {label}",
                lambda liver=liver, a=p_internal, b=p_external: _pipeline(liver, a, b),
            ),
            (
                f"contour.spherical_contour cut, {label}",
                lambda liver=liver, a=p_internal, b=p_external: contour.spherical_contour(liver, a, b),
            ),
            (
                f"efa.fit + resample 100 ({len(points)} points), {label}",
                lambda p=points: efa.fit(p).resample(100),
            ),
            (
                f"contour.spherical_contour band, {label}",
                lambda liver=liver, a=p_internal, b=p_external: contour.spherical_contour(
                    liver, a, b, mode="band"
                ),
            ),
            (
                f"contour.initial_reference_points, {label}",
                lambda liver=liver, t=tumours: contour.initial_reference_points(liver, t),
            ),
            (
                f"contour.closed_curve_on_surface 200 samples, {label}",
                lambda liver=liver, c=control: contour.closed_curve_on_surface(liver, c),
            ),
        ]
    return result


def _distance_to_polyline(queries: np.ndarray, loop: np.ndarray) -> np.ndarray:
    """Distance of each query point to a closed polyline (all segments, vectorised)."""
    start, direction = loop, np.roll(loop, -1, axis=0) - loop
    relative = queries[:, None, :] - start[None]
    s = np.clip(
        np.einsum("qsk,sk->qs", relative, direction) / np.einsum("sk,sk->s", direction, direction), 0, 1
    )
    return np.linalg.norm(relative - s[..., None] * direction[None], axis=2).min(axis=1)


def accuracy_report() -> list[str]:
    """Reconstruction error of the smoothed contour against the exact cut, per surface."""
    lines = []
    for label, liver, tumours in _inputs():
        p_internal, p_external = contour.initial_reference_points(liver, tumours)
        loop = contour.spherical_contour(liver, p_internal, p_external)
        for power in (0.999, 0.9999, 0.99999):
            series = efa.fit(loop.points, power=power)
            smooth = series.resample(1000)
            away = _distance_to_polyline(smooth, loop.points)
            back = _distance_to_polyline(loop.points, smooth)
            arcs = np.linalg.norm(
                np.diff(series.resample(100), axis=0, append=series.resample(100)[:1]), axis=1
            )
            lines.append(
                f"{label}: {len(loop.points)} cut points, cut length {loop.length_mm:.1f} mm; "
                f"power {power}: K = {series.order}, smoothed length {series.length_mm():.1f} mm, "
                f"distance to the cut mean {away.mean():.3f} / max {max(away.max(), back.max()):.3f} mm, "
                f"chords of 100 points {arcs.min():.3f}..{arcs.max():.3f} mm"
            )
    return lines


if __name__ == "__main__":
    print("\n".join(accuracy_report()))
