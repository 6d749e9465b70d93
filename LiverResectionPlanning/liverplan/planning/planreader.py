"""Reading a plan file: the checked, validated document of docs/plan-format.md.

Only JSON is read (no pickle, no eval). Loading checks the text (size, nesting depth,
number lengths) before parsing, then validates every field (types, ranges, sizes) and
raises :class:`liverplan.InputError` naming the file and the field that is wrong. Schema 1
(one resection, liverplan 0.1) is read as a one-resection plan; a newer schema than this
liverplan knows is refused (update liverplan to read it).

:mod:`liverplan.planning.planfile` holds the format's name and schema version and writes
plan files; this module reads them and imports it, never the other way round.
:mod:`liverplan.planning.plan` builds the plan objects from the validated document
(:func:`read_plan_document`).
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from .planfile import FORMAT, SCHEMA_VERSION

__all__ = [
    "read_plan_document",
    "plan_document_from_json_string",
    "load_json_text",
]


#: Limits of a plan file (docs/plan-format.md): bytes, nesting depth, digits of an integer.
MAX_BYTES, MAX_DEPTH, MAX_DIGITS = 64_000_000, 16, 30
_MAX_ITEMS = {"warnings": 1000, "text": 10_000, "contour": 100_000, "curve": 10_000, "net": 100, "knots": 300}

class _TooLong(ValueError):
    pass


def _integer(text: str) -> int:
    if len(text.lstrip("-")) > MAX_DIGITS:
        raise _TooLong(f"an integer of {len(text)} digits (at most {MAX_DIGITS})")
    return int(text)


def _constant(text: str):
    raise _TooLong(f"{text} is not a JSON number")


_STRINGS = re.compile(r'"(?:[^"\\]|\\.)*"')


def load_json_text(text: str, *, source: str = "plan") -> Any:
    """Parse JSON text within this module's limits (size, nesting depth, number lengths)."""
    if len(text) > MAX_BYTES:
        raise InputError(f"{source}: larger than {MAX_BYTES} bytes: not a plan file")
    skeleton = np.frombuffer(_STRINGS.sub("", text).encode("utf-8", "replace"), dtype=np.uint8)
    step = np.isin(skeleton, (ord("["), ord("{"))).astype(np.int64) - np.isin(skeleton, (ord("]"), ord("}")))
    depth = int(np.cumsum(step).max(initial=0))
    if depth > MAX_DEPTH:
        raise InputError(f"{source}: nested {depth} levels deep (a plan file has at most {MAX_DEPTH}): the file is corrupt")
    try:
        return json.loads(text, parse_int=_integer, parse_constant=_constant)
    except json.JSONDecodeError as exc:
        raise InputError(f"{source}: not valid JSON ({exc.msg} at line {exc.lineno}): the file is corrupt") from None
    except (ValueError, RecursionError) as exc:
        raise InputError(f"{source}: not a valid plan file ({exc})") from None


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
        if kind is not None and (not isinstance(value, kind) or isinstance(value, bool) and bool not in _kinds(kind)):
            raise self.fail(f"{where}.{key}", f"expected {_kind_name(kind)}, got {type(value).__name__}")
        return value

    def only(self, data: dict, keys, where: str) -> None:
        unknown = set(data) - set(keys)
        if unknown:
            raise self.fail(where, f"unknown fields {sorted(unknown)[:10]}")

    def texts(self, value, where: str) -> tuple[str, ...]:
        if value is None:
            return ()
        if not isinstance(value, list) or len(value) > _MAX_ITEMS["warnings"]:
            raise self.fail(where, f"expected a list of at most {_MAX_ITEMS['warnings']} strings, got {type(value).__name__}")
        if not all(isinstance(v, str) and len(v) <= _MAX_ITEMS["text"] for v in value):
            raise self.fail(where, f"expected strings of at most {_MAX_ITEMS['text']} characters")
        return tuple(value)

    def number(self, value, where: str, *, integer: bool = False, low: float = -1e9, high: float = 1e9):
        if isinstance(value, bool) or not isinstance(value, int if integer else (int, float)):
            raise self.fail(where, f"expected {'an integer' if integer else 'a number'}, got {type(value).__name__}")
        if not (math.isfinite(value) and low <= value <= high):
            raise self.fail(where, f"expected a value from {low:g} to {high:g}, got {value}")
        return value

    def points(self, value, where: str, *, count: int | None = None, limit: int = 100_000) -> np.ndarray:
        if not isinstance(value, list) or len(value) > limit:
            raise self.fail(where, f"expected a list of at most {limit} [x, y, z] points")
        try:
            array = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError, OverflowError):
            raise self.fail(where, "expected a list of [x, y, z] numbers") from None
        if array.ndim == 1 and array.shape == (3,) and count == 1 and np.all(np.isfinite(array)):
            return array
        if count == 1 or array.ndim != 2 or array.shape[1] != 3 or not np.all(np.isfinite(array)):
            raise self.fail(where, f"expected finite [x, y, z] {'point' if count == 1 else 'points'}, got shape {array.shape}")
        return array


def _kinds(kind) -> tuple:
    return kind if isinstance(kind, tuple) else (kind,)


def _kind_name(kind) -> str:
    return " or ".join({dict: "an object", list: "a list", str: "a string", int: "a number", float: "a number"}.get(k, k.__name__) for k in _kinds(kind))


def plan_document_from_json_string(text: str, *, source: str = "plan") -> dict[str, Any]:
    """The validated document of a plan file's text (schema 1 read as schema 2).

    Returns a dict with ``source``, ``case_name``, ``inputs``, ``version``,
    ``resections`` (dicts with ``name``, ``method``, ``tumours``, ``parameters`` (raw,
    checked by :meth:`PlanParameters.from_dict`), ``p_internal``, ``p_external``,
    ``curve_points``, ``contour_points``, ``efa``, ``surface`` (object),
    ``planning_warnings``), ``results`` (None or ``volumes``, ``margins`` (Margin),
    ``vessel_contacts`` (VesselContact), ``resections``, ``tumour_resections``,
    ``findings``), ``evaluation_warnings``, ``timings``.
    """
    return _document(load_json_text(text, source=source), _Reader(source))


def read_plan_document(path) -> dict[str, Any]:
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: plan file not found")
    if path.stat().st_size > MAX_BYTES:
        raise InputError(f"{path}: larger than {MAX_BYTES} bytes: not a plan file")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a text file: the plan file is corrupt") from None
    return plan_document_from_json_string(text, source=str(path))


_TOP_V1 = ("format", "schema_version", "liverplan_version", "frame", "units", "case", "parameters", "reference_points",
           "curve_points", "contour", "surface", "results", "planning_warnings", "evaluation_warnings", "timings_s")
_TOP_V2 = ("format", "schema_version", "liverplan_version", "frame", "units", "case", "resections", "results",
           "evaluation_warnings", "timings_s")
_RESECTION_KEYS = ("name", "method", "tumours", "parameters", "reference_points", "curve_points", "contour", "surface",
                   "planning_warnings")


def _document(data: Any, read: _Reader) -> dict[str, Any]:
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise read.fail("format", f"not a liverplan plan file (expected \"format\": \"{FORMAT}\")")
    version = data.get("schema_version")
    if isinstance(version, bool) or not isinstance(version, int):
        raise read.fail("schema_version", f"expected an integer, got {type(version).__name__}")
    if version > SCHEMA_VERSION:
        raise read.fail(
            "schema_version",
            f"the plan uses schema {version}, newer than this liverplan reads ({SCHEMA_VERSION}): update liverplan",
        )
    if version < 1:
        raise read.fail("schema_version", f"unknown schema version {version} (this liverplan reads 1 and 2)")
    read.only(data, _TOP_V1 if version == 1 else _TOP_V2, "plan")
    if version == 1:
        items = [{
            "name": "", "method": (data.get("parameters") or {}).get("method", "sphere"), "tumours": None,
            **{key: data.get(key) for key in _RESECTION_KEYS[3:8]},
            "planning_warnings": data.get("planning_warnings"),
        }]
        where = ["plan"]
    else:
        items = read.get(data, "resections", list, "plan")
        if not 1 <= len(items) <= 16:
            raise read.fail("resections", f"expected 1 to 16 resections, got {len(items)}")
        where = [f"resections[{n}]" for n in range(len(items))]
    case = read.get(data, "case", dict, "plan")
    read.only(case, ("name", "inputs"), "case")
    name = read.get(case, "name", str, "case")
    if len(name) > 500:
        raise read.fail("case.name", "longer than 500 characters")
    return {
        "source": read.source,
        "case_name": name,
        "inputs": _inputs(read.get(case, "inputs", dict, "case", optional=True) or {}, read),
        "version": str(data.get("liverplan_version", "unknown"))[:50],
        "resections": [_resection(item, read, at) for item, at in zip(items, where)],
        "results": _results(read.get(data, "results", dict, "plan", optional=True), read, len(items)),
        "evaluation_warnings": read.texts(data.get("evaluation_warnings"), "evaluation_warnings"),
        "timings": _timings(data.get("timings_s"), read),
    }


def _inputs(inputs: dict, read: _Reader) -> dict:
    if len(inputs) > 100:
        raise read.fail("case.inputs", "more than 100 inputs")
    for key, record in inputs.items():
        where = f"case.inputs.{key[:50]}"
        if len(key) > 500 or not isinstance(record, dict):
            raise read.fail(where, "expected {\"path\": ..., \"sha256\": ...}")
        read.only(record, ("path", "sha256"), where)
        digest = read.get(record, "sha256", str, where)
        if not re.fullmatch(r"[0-9a-f]{64}", digest):
            raise read.fail(f"{where}.sha256", "expected 64 hexadecimal digits")
        if not isinstance(record.get("path", ""), str) or len(record.get("path", "")) > 1000:
            raise read.fail(f"{where}.path", "expected a file name")
    return inputs


def _resection(item: Any, read: _Reader, where: str) -> dict[str, Any]:
    from ..stages.surface import surface_from_dict

    if not isinstance(item, dict):
        raise read.fail(where, "expected an object")
    read.only(item, _RESECTION_KEYS, where)
    method = read.get(item, "method", str, where)
    if method not in ("sphere", "curve", "auto"):
        raise read.fail(f"{where}.method", f"expected sphere, curve or auto, got {method[:30]!r}")
    tumours = item.get("tumours")
    if tumours is not None:
        if not isinstance(tumours, list) or not 1 <= len(tumours) <= 1000:
            raise read.fail(f"{where}.tumours", "expected a non-empty list of tumour indices or null")
        tumours = tuple(read.number(t, f"{where}.tumours", integer=True, low=0, high=99_999) for t in tumours)
    name = item.get("name") or ""
    if not isinstance(name, str) or len(name) > 200:
        raise read.fail(f"{where}.name", "expected a string of at most 200 characters")
    contour = read.get(item, "contour", dict, where)
    read.only(contour, ("points", "efa"), f"{where}.contour")
    efa = read.get(contour, "efa", dict, f"{where}.contour")
    for key, value in efa.items():
        read.number(value, f"{where}.contour.efa.{key[:30]}")
    surface_data = read.get(item, "surface", dict, where)
    _check_surface(surface_data, read, f"{where}.surface")
    try:
        surface = surface_from_dict(surface_data)
    except (InputError, KeyError, TypeError, ValueError, IndexError, OverflowError) as exc:
        raise read.fail(f"{where}.surface", str(exc)[:300]) from None
    reference = read.get(item, "reference_points", dict, where, optional=True)
    p_internal = p_external = None
    if reference is not None:
        read.only(reference, ("p_internal", "p_external"), f"{where}.reference_points")
        p_internal = read.points(read.get(reference, "p_internal", list, "reference_points"), f"{where}.p_internal", count=1)
        p_external = read.points(read.get(reference, "p_external", list, "reference_points"), f"{where}.p_external", count=1)
    curve = read.get(item, "curve_points", list, where, optional=True)
    return {
        "name": name,
        "method": method,
        "tumours": tumours,
        "parameters": read.get(item, "parameters", dict, where),
        "p_internal": p_internal,
        "p_external": p_external,
        "curve_points": None if curve is None else read.points(curve, f"{where}.curve_points", limit=_MAX_ITEMS["curve"]),
        "contour_points": read.points(read.get(contour, "points", list, "contour"), f"{where}.contour.points"),
        "efa": efa,
        "surface": surface,
        "planning_warnings": read.texts(item.get("planning_warnings"), f"{where}.planning_warnings"),
    }


def _check_surface(data: dict, read: _Reader, where: str) -> None:
    read.only(data, ("type", "degree", "control_points", "knots", "weights", "fit_rms_mm", "fit_max_mm"), where)
    net = read.get(data, "control_points", list, where)
    try:
        array = np.asarray(net, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        raise read.fail(f"{where}.control_points", "expected an (n, m, 3) grid of numbers") from None
    limit = _MAX_ITEMS["net"]
    if array.ndim != 3 or array.shape[2] != 3 or not 2 <= min(array.shape[:2]) <= max(array.shape[:2]) <= limit:
        raise read.fail(f"{where}.control_points", f"expected an (n, m, 3) grid with 2 <= n, m <= {limit}, got {array.shape}")
    if not np.all(np.isfinite(array)) or np.abs(array).max() > 1e6:
        raise read.fail(f"{where}.control_points", "expected finite coordinates (mm, at most 1e6)")
    for key in ("knots", "weights", "degree"):
        value = data.get(key)
        if value is None:
            continue
        flat = np.asarray(value, dtype=object).ravel() if isinstance(value, list) else None
        if flat is None or len(flat) > limit * limit or not all(_is_number_list(v) for v in flat):
            raise read.fail(f"{where}.{key}", "expected lists of numbers")
    for key in ("fit_rms_mm", "fit_max_mm"):
        if data.get(key) is not None:
            read.number(data[key], f"{where}.{key}", low=0)


def _is_number_list(value) -> bool:
    if isinstance(value, list):
        return len(value) <= _MAX_ITEMS["knots"] and all(_is_number_list(v) for v in value)
    return not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value)


def _results(results: dict | None, read: _Reader, count: int) -> dict[str, Any] | None:
    from ..stages.margins import Margin, VesselContact

    if results is None:
        return None
    read.only(results, ("volumes", "resections", "margins", "vessel_contacts", "tumour_resections", "findings"), "results")
    volumes = read.get(results, "volumes", dict, "results")
    if len(volumes) > 50:
        raise read.fail("results.volumes", "too many fields")
    for key in ("resected_ml", "remnant_ml", "total_ml", "remnant_percent"):
        read.get(volumes, key, (int, float), "results.volumes")
    for key, value in volumes.items():
        if isinstance(value, list):
            [read.number(v, f"results.volumes.{key[:30]}") for v in value[:3]]
        elif value is not None:
            read.number(value, f"results.volumes.{key[:30]}")
    margins = read.get(results, "margins", list, "results")
    contacts = read.get(results, "vessel_contacts", list, "results")
    if len(margins) > 1000 or len(contacts) > 100_000:
        raise read.fail("results", "too many margins or vessel contacts")
    per_resection = results.get("resections") or []
    if not isinstance(per_resection, list) or len(per_resection) not in (0, count):
        raise read.fail("results.resections", f"expected one entry per resection ({count})")
    for number, entry in enumerate(per_resection):
        _check_flat(entry, read, f"results.resections[{number}]")
    owners = results.get("tumour_resections") or []
    if not isinstance(owners, list) or len(owners) > 1000:
        raise read.fail("results.tumour_resections", "expected a list")
    for owner in owners:
        if owner is not None:
            read.number(owner, "results.tumour_resections", integer=True, low=0, high=count - 1)
    return {
        "volumes": volumes,
        "margins": tuple(_dataclass_from(Margin, m, read, f"results.margins[{n}]") for n, m in enumerate(margins)),
        "vessel_contacts": tuple(
            _dataclass_from(VesselContact, c, read, f"results.vessel_contacts[{n}]") for n, c in enumerate(contacts)
        ),
        "resections": tuple(per_resection),
        "tumour_resections": tuple(owners),
        "findings": read.texts(results.get("findings"), "results.findings"),
    }


def _check_flat(entry, read: _Reader, where: str) -> None:
    """A per-resection result: numbers, short strings, null or flat lists of numbers."""
    if not isinstance(entry, dict) or len(entry) > 50:
        raise read.fail(where, "expected an object")
    for key, value in entry.items():
        ok = value is None or isinstance(value, str) and len(value) <= 200 or (
            _is_number_list(value) if isinstance(value, list) else
            not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value)
        )
        if not ok:
            raise read.fail(f"{where}.{key[:30]}", f"expected a number or a list of numbers, got {type(value).__name__}")


def _timings(value, read: _Reader) -> dict:
    if value is None:
        return {}
    if not isinstance(value, dict) or len(value) > 1000:
        raise read.fail("timings_s", "expected an object of stage -> seconds")
    for key, seconds in value.items():
        read.number(seconds, f"timings_s.{key[:30]}", low=0)
    return value


def _dataclass_from(cls, data, read: _Reader, where: str):
    """Rebuild a result dataclass from its JSON fields, each checked against its type."""
    if not isinstance(data, dict):
        raise read.fail(where, "expected an object")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = set(data) - set(fields)
    if unknown:
        raise read.fail(where, f"unknown fields {sorted(unknown)[:10]}")
    values = {}
    for name, value in data.items():
        kind = str(fields[name].type)
        if "ndarray" in kind:
            values[name] = read.points(value, f"{where}.{name}", count=1) if value is not None else None
        elif value is not None or "None" not in kind:
            try:
                values[name] = parameter_value(name, value, kind)
            except InputError as exc:
                raise read.fail(where, str(exc)) from None
        else:
            values[name] = None
    try:
        return cls(**values)
    except TypeError as exc:
        raise read.fail(where, str(exc)) from None


#: Largest value of an integer parameter read from a file (sizes are bounded again where used).
_MAX_PARAMETER_INT = 100_000


def parameter_value(key: str, value, annotation: str):
    """A JSON value checked against a PlanParameters field's annotation ("float | None",
    "tuple[int, int]", ...)."""
    kind = str(annotation).replace(" ", "")
    optional = kind.endswith("|None")
    kind = kind.removesuffix("|None")
    if value is None:
        if optional:
            return None
        raise InputError(f'"{key}": must not be null')
    if kind.startswith("tuple["):
        items = kind[len("tuple["):-1].split(",")
        if not isinstance(value, list) or len(value) != len(items):
            raise InputError(f'"{key}": expected a list of {len(items)} numbers, got {_short(value)}')
        return tuple(parameter_value(f"{key}[{i}]", v, item) for i, (v, item) in enumerate(zip(value, items)))
    if kind == "str":
        if not isinstance(value, str) or len(value) > 100:
            raise InputError(f'"{key}": expected a short string, got {_short(value)}')
        return value
    if kind == "bool":
        if not isinstance(value, bool):
            raise InputError(f'"{key}": expected true or false, got {_short(value)}')
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(f'"{key}": expected a number, got {_short(value)}')
    if kind == "int":
        if not isinstance(value, int) or not 0 <= value <= _MAX_PARAMETER_INT:
            raise InputError(f'"{key}": expected an integer from 0 to {_MAX_PARAMETER_INT}, got {_short(value)}')
        return value
    if not np.isfinite(value) or abs(value) > 1e6:
        raise InputError(f'"{key}": expected a finite number of at most 1e6 in size, got {_short(value)}')
    return float(value)


def _short(value) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."
