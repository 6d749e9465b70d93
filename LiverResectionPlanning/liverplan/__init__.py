"""liverplan: parenchyma-sparing liver resection planning.

The package is grouped by layer; a layer imports only the layers above it in this list::

    errors      the exception hierarchy (imports nothing of liverplan)
    kernels     geometry kernels: meshes, distances, B-splines, EFA, grids, barriers
    cases       a patient case: its structures, file formats and folder layouts, phantoms
    stages      the stages of METHOD.md: contour, filling, surface, volumetry, margins
    planning    plans: one or several resections, proposals, plan files, anatomical plans
    outputs     reports, renders, resectograms, atomic output folders
    cohort      batch planning and cohort statistics
    commands    what each command of the ``liverplan`` command line does
    cli         the ``liverplan`` command line: its parser and entry

Every module is also reachable by its own name, imported on first use, so
``import liverplan`` stays fast::

    import liverplan as lp
    case = lp.phantom.ellipsoid_case()          # liverplan.cases.phantom
    pi, pe = lp.contour.initial_reference_points(case.liver, case.tumours)
"""

from __future__ import annotations

import importlib
from typing import Any

from .cases.case import Case
from .errors import (
    InputError,
    InvalidPlanError,
    LiverPlanError,
    ResectionLeakError,
    TumourCutError,
)

__version__ = "0.1.0"

#: The layer subpackages, in import order (each imports only those before it).
LAYERS = ("kernels", "cases", "stages", "planning", "outputs", "cohort")

#: {module name: path in the package}; ``lp.<name>`` imports it on first use.
_SUBMODULES = {
    "errors": "errors",
    "cli": "cli",
    "commands": "commands",
    **{name: f"kernels.{name}" for name in ("barrier", "bspline", "distance", "distance_grid", "efa", "folds", "geometry", "gridmesh", "grids", "sides", "validation")},
    **{name: f"cases.{name}" for name in ("case", "casefiles", "io", "layouts", "names", "phantom")},
    **{
        name: f"stages.{name}"
        for name in (
            "contour", "extension", "filling", "labelmaps", "margins", "multivolumetry", "preview", "sphere_search",
            "surface", "volumetry",
        )
    },
    **{
        name: f"planning.{name}"
        for name in ("pipeline", "plan", "planfile", "planner", "planreader", "proposal", "resections", "segments")
    },
    **{
        name: f"outputs.{name}"
        for name in (
            "folders", "opengl", "render", "report", "report_geometry", "report_tables", "resectogram",
            "resectogram_drawing",
        )
    },
    **{name: f"cohort.{name}" for name in ("batch", "stattests", "study")},
}
# Names re-exported from submodules, resolved lazily: {public name: module}.
_LAZY_NAMES = {
    "plan_resection": "planner",
    "ResectionPlan": "plan",
    "read_case": "layouts",
    "propose_resections": "proposal",
    "Proposal": "proposal",
}

__all__ = [
    "Case",
    "InputError",
    "InvalidPlanError",
    "LiverPlanError",
    "ResectionLeakError",
    "TumourCutError",
    "__version__",
    *LAYERS,
    *_SUBMODULES,
    *_LAZY_NAMES,
]


def __getattr__(name: str) -> Any:
    if name in LAYERS:
        return importlib.import_module(f".{name}", __name__)
    if name in _SUBMODULES:
        return importlib.import_module(f".{_SUBMODULES[name]}", __name__)
    if name in _LAZY_NAMES:
        module = importlib.import_module(f".{_SUBMODULES[_LAZY_NAMES[name]]}", __name__)
        return getattr(module, name)
    raise AttributeError(f"module 'liverplan' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
