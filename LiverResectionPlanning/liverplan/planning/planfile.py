"""The plan file: its format name, schema version and writing (docs/plan-format.md).

Only JSON is written (no pickle): :func:`plan_to_dict` is the schema-2 document of a plan,
:func:`write_plan` saves it, :func:`plan_summary` gives its numbers as plain JSON types, and
:func:`input_identity` / :func:`changed_inputs` record and compare the case files a plan was
made from. Reading and validating a plan file is :mod:`liverplan.planning.planreader`,
which imports this module (never the other way round).

This module reads a plan's attributes when writing; :mod:`liverplan.planning.plan` builds the
plan objects, so neither imports the other in a circle.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "FORMAT",
    "SCHEMA_VERSION",
    "plan_to_dict",
    "plan_to_json_string",
    "write_plan",
    "plan_summary",
    "json_types",
    "input_identity",
    "changed_inputs",
]

FORMAT = "liverplan-resection-plan"
SCHEMA_VERSION = 2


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
    """Numbers of a plan as plain JSON types (volumes, margins, contacts, warnings, and
    one entry per resection under ``resections``)."""
    return {
        "case": plan.case_name,
        "method": plan.parameters.method,
        "surface": plan.parameters.surface,
        "evaluated": plan.evaluated,
        "valid": not plan.findings and not any(m.cuts_tumour for m in plan.margins),
        "volumes": json_types(plan.volumes) if plan.volumes is not None else None,
        "margins": [json_types(m) for m in plan.margins],
        "vessel_contacts": [json_types(c) for c in plan.vessel_contacts],
        "resections": [
            dict(
                {"name": r.name or f"resection {n + 1}", "method": r.method, "surface": r.parameters.surface,
                 "tumours": list(r.tumours) if r.tumours is not None else None, "fit": json_types(r.fit)},
                **json_types(dict(results)),
            )
            for n, (r, results) in enumerate(zip(plan.resections, plan.resection_volumes or [{}] * len(plan.resections)))
        ],
        "findings": list(plan.findings),
        "warnings": list(plan.warnings),
        "timings_s": json_types(plan.timings),
    }


def _resection_to_dict(resection) -> dict[str, Any]:
    reference = None
    if resection.p_internal is not None:
        reference = {"p_internal": json_types(resection.p_internal), "p_external": json_types(resection.p_external)}
    return {
        "name": resection.name,
        "method": resection.method,
        "tumours": list(resection.tumours) if resection.tumours is not None else None,
        "parameters": resection.parameters.to_dict(),
        "reference_points": reference,
        "curve_points": json_types(resection.curve_points) if resection.curve_points is not None else None,
        "contour": {"points": json_types(resection.contour_points), "efa": json_types(resection.efa)},
        "surface": json_types(resection.surface.to_dict()),
        "planning_warnings": list(resection.planning_warnings),
    }


def plan_to_dict(plan) -> dict[str, Any]:
    """The schema-2 document of a plan (docs/plan-format.md)."""
    results = None
    if plan.evaluated:
        results = {
            "volumes": json_types(plan.volumes),
            "resections": json_types(list(plan.resection_volumes)),
            "margins": [json_types(m) for m in plan.margins],
            "vessel_contacts": [json_types(c) for c in plan.vessel_contacts],
            "tumour_resections": list(plan.tumour_resections),
            "findings": list(plan.findings),
        }
    return {
        "format": FORMAT,
        "schema_version": SCHEMA_VERSION,
        "liverplan_version": plan.version,
        "frame": "LPS",
        "units": {"length": "mm", "volume": "ml"},
        "case": {"name": plan.case_name, "inputs": json_types(plan.inputs)},
        "resections": [_resection_to_dict(r) for r in plan.resections],
        "results": results,
        "evaluation_warnings": list(plan.evaluation_warnings),
        "timings_s": json_types(plan.timings),
    }


def plan_to_json_string(plan) -> str:
    return json.dumps(plan_to_dict(plan), indent=1, allow_nan=False)


def write_plan(plan, path) -> Path:
    from ..cases.io import write_text

    return write_text(path, plan_to_json_string(plan) + "\n")


def changed_inputs(inputs: dict, case) -> list[str]:
    """Every difference between the recorded inputs and the case's files: changed
    content, recorded inputs the case no longer has (a renamed file included: matched by
    its content when unchanged) and inputs the plan did not record."""
    from ..cases.io import sha256_of

    if not inputs:
        return []
    current = {}
    for name, path in case.sources.items():
        try:
            current[name] = sha256_of(path)
        except OSError:
            current[name] = None
    changed = []
    unmatched = dict(current)
    for name, record in inputs.items():
        digest = record.get("sha256") if isinstance(record, dict) else None
        if name in current:
            unmatched.pop(name, None)
            if current[name] != digest:
                changed.append(f"{name} (content changed)")
            continue
        renamed = [other for other, value in unmatched.items() if value == digest and other not in inputs]
        if renamed:
            unmatched.pop(renamed[0])
            changed.append(f"{name} (renamed to {renamed[0].split(':')[-1]}, same content)")
        else:
            changed.append(f"{name} (missing from the case: renamed or removed)")
    changed += [f"{name} (not in the plan's inputs)" for name in unmatched if name not in inputs]
    # Tumours are numbered in the order of their files: the same files in another order
    # would give a resection's tumour indices to other tumours.
    before = [r.get("sha256") for n, r in inputs.items() if n.startswith("tumour:") and isinstance(r, dict)]
    after = [d for n, d in current.items() if n.startswith("tumour:")]
    if sorted(before) == sorted(after) and before != after:
        changed.append("the tumour files are numbered in another order than when the plan was made")
    return changed


def input_identity(case) -> dict:
    """Name, file name and SHA-256 of every file the case was read from."""
    from pathlib import Path

    from ..cases.io import sha256_of

    return {name: {"path": Path(path).name, "sha256": sha256_of(path)} for name, path in case.sources.items()}
