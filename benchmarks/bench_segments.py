"""Vascular territories, anatomical plans and cohort statistics."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from liverplan import geometry, layouts, phantom, segments, study


def _case_dir() -> Path | None:
    folder = Path(os.environ.get("LIVERPLAN_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))
    case_dir = folder / "liver-case-a"
    return case_dir if (case_dir / "liver.vtk").is_file() else None


def _cohort_rows(n_cases: int = 200) -> list[dict]:
    rng = np.random.default_rng(0)
    rows = []
    for index in range(n_cases):
        total = rng.normal(1600, 200)
        for method, resected in (("AR", rng.normal(600, 90)), ("PSR", rng.normal(240, 60))):
            rows += [{"case": f"c{index}", "method": method, "tumour": "", "resected_ml": resected,
                      "remnant_ml": total - resected, "remnant_percent": 100 * (total - resected) / total}]  # fmt: skip
            rows += [
                {"case": f"c{index}", "method": method, "tumour": "1", "margin_mm": rng.exponential(8.0)}
            ]
    return rows


def stages():
    result = []
    case = phantom.territory_case(spacing_mm=1.0)
    branches = case.truth["branches_mm"]
    territories = segments.vascular_territories(case.liver_label, branches)
    result += [
        ("segments.vascular_territories phantom 1 mm (1.6 M voxels)",
         lambda: segments.vascular_territories(case.liver_label, branches)),
        ("segments.anatomical_plan phantom 1 mm", lambda: segments.anatomical_plan(territories, case.tumours)),
    ]  # fmt: skip
    case_dir = _case_dir()
    if case_dir is not None:
        from scipy.cluster.vq import kmeans2

        real = layouts.read_case(case_dir)
        label = real.labelmap(1.0)
        portal = geometry.points_of(real.vessels["portal"])
        # No segment labels ship with the case: eight spatial groups of the portal vein's
        # points stand in for the eight Couinaud branches (same sizes, same query cost).
        _, groups = kmeans2(portal, 8, seed=1, minit="++")
        real_branches = {k + 1: portal[groups == k] for k in range(8)}
        real_territories = segments.vascular_territories(label, real_branches)
        result += [
            ("segments.vascular_territories liver-case-a 1 mm (2.3 M voxels, 5k branch points)",
             lambda: segments.vascular_territories(label, real_branches)),
            ("segments.anatomical_plan liver-case-a 1 mm",
             lambda: segments.anatomical_plan(real_territories, real.tumours, liver=real.liver)),
        ]  # fmt: skip
    rows = _cohort_rows()
    result += [("study.compare 4 metrics, 200 cases", lambda: study.compare(rows))]
    return result
