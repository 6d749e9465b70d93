"""The plan file: a versioned JSON document (docs/plan-format.md).

Only JSON is read and written (no pickle, no eval). Loading validates the document and
raises :class:`liverplan.InputError` naming the file and the field that is wrong. A plan
of a newer schema than this liverplan knows is refused (update liverplan to read it).
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from .errors import InputError

__all__ = [
    "FORMAT",
    "SCHEMA_VERSION",
    "plan_to_dict",
    "plan_from_dict",
    "plan_to_json_string",
    "plan_from_json_string",
    "write_plan",
    "read_plan",
    "plan_summary",
    "json_types",
]

FORMAT = "liverplan-resection-plan"
SCHEMA_VERSION = 1


def json_types(value: Any) -> Any:
    """Convert numpy values and dataclasses to JSON types; drop images and meshes."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {
            f.name: json_types(getattr(value, f.name))
            for f in dataclasses.fields(value)
            if _is_serialisable(getattr(value, f.name))
        }
    if isinstance(value, np.ndarray):
        return json_types(value.tolist())
    if isinstance(value, (np.floating, float)):
        number = float(value)
        return number if math.isfinite(number) else None
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.bool_,)):
        return bool(value)
    if isinstance(value, dict):
        return {str(k): json_types(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_types(v) for v in value]
    return value


def _is_serialisable(value: Any) -> bool:
    module = type(value).__module__
    return not (module.startswith("SimpleITK") or module.startswith("vtk"))


def plan_summary(plan) -> dict[str, Any]:
    """Numbers of a plan as plain JSON types (volumes, margins, contacts, warnings)."""
    return {
        "case": plan.case_name,
        "method": plan.parameters.method,
        "surface": plan.parameters.surface,
        "evaluated": plan.evaluated,
        "volumes": json_types(plan.volumes) if plan.volumes is not None else None,
        "margins": [json_types(m) for m in plan.margins],
        "vessel_contacts": [json_types(c) for c in plan.vessel_contacts],
        "warnings": list(plan.warnings),
        "timings_s": json_types(plan.timings),
    }


def plan_to_dict(plan) -> dict[str, Any]:
    from .surface import BezierSurface  # noqa: F401  (the surface type must be importable)

    reference = None
    if plan.p_internal is not None:
        reference = {"p_internal": json_types(plan.p_internal), "p_external": json_types(plan.p_external)}
    results = None
    if plan.evaluated:
        results = {
            "volumes": json_types(plan.volumes),
            "margins": [json_types(m) for m in plan.margins],
            "vessel_contacts": [json_types(c) for c in plan.vessel_contacts],
        }
    return {
        "format": FORMAT,
        "schema_version": SCHEMA_VERSION,
        "liverplan_version": plan.version,
        "frame": "LPS",
        "units": {"length": "mm", "volume": "ml"},
        "case": {"name": plan.case_name, "inputs": json_types(plan.inputs)},
        "parameters": plan.parameters.to_dict(),
        "reference_points": reference,
        "curve_points": json_types(plan.curve_points) if plan.curve_points is not None else None,
        "contour": {"points": json_types(plan.contour_points), "efa": json_types(plan.efa)},
        "surface": json_types(plan.surface.to_dict()),
        "results": results,
        "planning_warnings": list(plan.planning_warnings),
        "evaluation_warnings": list(plan.evaluation_warnings),
        "timings_s": json_types(plan.timings),
    }


def plan_to_json_string(plan) -> str:
    return json.dumps(plan_to_dict(plan), indent=1, allow_nan=False)


def write_plan(plan, path) -> Path:
    from .io import write_text

    return write_text(path, plan_to_json_string(plan) + "\n")


class _Reader:
    """Field access with errors that name the source and the field."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, where: str, message: str) -> InputError:
        return InputError(f"{self.source}: {where}: {message}")

    def get(self, data: dict, key: str, kind, where: str, *, optional: bool = False):
        if not isinstance(data, dict):
            raise self.fail(where, "expected an object")
        if key not in data or data[key] is None:
            if optional:
                return None
            raise self.fail(f"{where}.{key}", "missing")
        value = data[key]
        if kind is not None and not isinstance(value, kind):
            raise self.fail(f"{where}.{key}", f"expected {getattr(kind, '__name__', kind)}, got {type(value).__name__}")
        return value

    def points(self, value, where: str, *, count: int | None = None) -> np.ndarray:
        try:
            array = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            raise self.fail(where, "expected a list of [x, y, z] numbers") from None
        if array.ndim == 1 and array.shape == (3,) and count == 1:
            return array
        if array.ndim != 2 or array.shape[1] != 3 or not np.all(np.isfinite(array)):
            raise self.fail(where, f"expected finite [x, y, z] points, got shape {array.shape}")
        return array


def plan_from_dict(data: Any, *, source: str = "plan"):
    from .margins import Margin, VesselContact
    from .plan import PlanParameters, ResectionPlan
    from .surface import surface_from_dict

    read = _Reader(source)
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise read.fail("format", f"not a liverplan plan file (expected \"format\": \"{FORMAT}\")")
    version = read.get(data, "schema_version", int, "plan")
    if version > SCHEMA_VERSION:
        raise read.fail(
            "schema_version",
            f"the plan uses schema {version}, newer than this liverplan reads ({SCHEMA_VERSION}): update liverplan",
        )
    if version < 1:
        raise read.fail("schema_version", f"unknown schema version {version}")
    case = read.get(data, "case", dict, "plan")
    try:
        parameters = PlanParameters.from_dict(read.get(data, "parameters", dict, "plan"))
    except (InputError, TypeError) as exc:
        raise read.fail("parameters", str(exc)) from None
    contour = read.get(data, "contour", dict, "plan")
    contour_points = read.points(read.get(contour, "points", list, "contour"), "contour.points")
    try:
        surface = surface_from_dict(read.get(data, "surface", dict, "plan"))
    except (InputError, KeyError, TypeError, ValueError) as exc:
        raise read.fail("surface", str(exc)) from None
    reference = read.get(data, "reference_points", dict, "plan", optional=True)
    p_internal = p_external = None
    if reference is not None:
        p_internal = read.points(read.get(reference, "p_internal", list, "reference_points"), "p_internal", count=1)
        p_external = read.points(read.get(reference, "p_external", list, "reference_points"), "p_external", count=1)
    curve = read.get(data, "curve_points", list, "plan", optional=True)
    results = read.get(data, "results", dict, "plan", optional=True)
    volumes, margins, contacts = None, (), ()
    if results is not None:
        volumes = read.get(results, "volumes", dict, "results")
        for key in ("resected_ml", "remnant_ml", "total_ml", "remnant_percent"):
            read.get(volumes, key, (int, float), "results.volumes")
        margins = tuple(_dataclass_from(Margin, m, read, "results.margins") for m in read.get(results, "margins", list, "results"))
        contacts = tuple(
            _dataclass_from(VesselContact, c, read, "results.vessel_contacts")
            for c in read.get(results, "vessel_contacts", list, "results")
        )
    return ResectionPlan(
        case_name=read.get(case, "name", str, "case"),
        parameters=parameters,
        contour_points=contour_points,
        efa=read.get(contour, "efa", dict, "contour"),
        surface=surface,
        inputs=read.get(case, "inputs", dict, "case", optional=True) or {},
        p_internal=p_internal,
        p_external=p_external,
        curve_points=read.points(curve, "curve_points") if curve is not None else None,
        volumes=volumes,
        margins=margins,
        vessel_contacts=contacts,
        planning_warnings=tuple(data.get("planning_warnings") or ()),
        evaluation_warnings=tuple(data.get("evaluation_warnings") or ()),
        timings=data.get("timings_s") or {},
        version=str(data.get("liverplan_version", "unknown")),
    )


def _dataclass_from(cls, data, read: _Reader, where: str):
    """Rebuild a result dataclass from its JSON fields (lists back to arrays)."""
    if not isinstance(data, dict):
        raise read.fail(where, "expected an object")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = set(data) - set(fields)
    if unknown:
        raise read.fail(where, f"unknown fields {sorted(unknown)}")
    values = {}
    for name, value in data.items():
        values[name] = np.asarray(value, dtype=np.float64) if isinstance(value, list) and value and not isinstance(value[0], dict) else value
    try:
        return cls(**values)
    except TypeError as exc:
        raise read.fail(where, str(exc)) from None


def plan_from_json_string(text: str, *, source: str = "plan"):
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f"{source}: not valid JSON ({exc.msg} at line {exc.lineno}): the file is corrupt") from None
    return plan_from_dict(data, source=source)


def read_plan(path):
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: plan file not found")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a text file: the plan file is corrupt") from None
    return plan_from_json_string(text, source=str(path))
