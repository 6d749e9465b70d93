"""I/O and voxelisation stages: reading the real case, labelmaps from meshes and back."""

from __future__ import annotations

import os
from pathlib import Path

from liverplan import geometry, io, layouts, phantom


def _case_dir() -> Path | None:
    folder = Path(os.environ.get("LIVERPLAN_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))
    case_dir = folder / "liver-case-a"
    return case_dir if (case_dir / "liver.vtk").is_file() else None


def stages():
    result = []
    case_dir = _case_dir()
    if case_dir is not None:
        case = layouts.read_case(case_dir)
        result += [
            ("layouts.read_case liver-case-a (5 meshes)", lambda: layouts.read_case(case_dir)),
            ("io.read_mesh liver.vtk (20k triangles)", lambda: io.read_mesh(case_dir / "liver.vtk")),
            ("case.labelmap liver-case-a at 1 mm", lambda: case.labelmap(1.0)),
            ("case.labelmap liver-case-a at 0.8 mm", lambda: case.labelmap(0.8)),
        ]
    ellipsoid = phantom.ellipsoid_case(vessels=False)
    result += [
        ("phantom.ellipsoid_case 1 mm", lambda: phantom.ellipsoid_case(vessels=False)),
        ("geometry.surface_from_label ellipsoid 1 mm", lambda: geometry.surface_from_label(ellipsoid.liver_label, (1, 2))),
        ("geometry.label_from_surface ellipsoid 1 mm", lambda: geometry.label_from_surface(ellipsoid.liver, ellipsoid.liver_label)),
    ]
    return result
