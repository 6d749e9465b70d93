"""Plans with several resections: the :class:`Resection` record, resection specifications
and the evaluation of every surface at once.

A :class:`~liverplan.planning.plan.ResectionPlan` holds an ordered list of resections (its
``resections`` property); one resection is the one-element case. Each resection has its
method, contour, fitted surface and the tumours it is meant to remove; the volumetry
labels the liver once with every surface as a barrier
(:func:`liverplan.stages.multivolumetry.multi_resection_volumes`), and each tumour's margin is
measured to the resection that removes it, with every other surface checked against it.

Resection specifications (command line ``--resection``, plan-spec JSON files, the
``resections=`` argument of :func:`liverplan.planning.planner.plan_resection`) are dicts::

    {"method": "sphere", "p_internal": [x, y, z], "p_external": [x, y, z], "tumours": [0]}
    {"method": "curve", "control_points": [[x, y, z], ...], "tumours": [1, 2]}
    {"method": "auto", "tumours": [0, 1], "name": "segment 8"}

plus, optionally, any :class:`~liverplan.planning.pipeline.PlanParameters` field for that resection
only. In these Python dicts tumours are 0-based indices into ``case.tumours``; what people
type and read numbers them from 1 (``--resection ...;tumours=1,2``, plan-spec JSON files,
messages, summaries): :func:`parse_resection` and :func:`read_plan_spec` convert. This
module imports no other planning module at import time: :mod:`liverplan.planning.plan` calls it.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from vtkmodules.vtkCommonDataModel import vtkPolyData

from ..errors import InputError

__all__ = [
    "Resection", "RESECTION_METHODS", "parse_resection", "read_plan_spec", "plan_several", "evaluate_several",
    "evaluate_resections", "plan_from_document",
]

RESECTION_METHODS = ("sphere", "curve", "auto")
#: Keys of a specification besides the PlanParameters fields.
SPEC_KEYS = ("method", "p_internal", "p_external", "control_points", "tumours", "name")
#: Largest plan-spec file read (bytes).
_MAX_SPEC_BYTES = 2_000_000


@dataclass(frozen=True, eq=False)
class Resection:
    """One resection of a plan.

    Attributes
    ----------
    method : "sphere", "curve" or "auto"
        Sphere from the reference points P_I / P_E, a closed curve drawn on the liver, or
        the automatic placement around its tumours.
    parameters : PlanParameters
        This resection's parameters (``parameters.method`` is "sphere" for "auto").
    contour_points : (m, 3) ndarray
        The smoothed, closed contour (LPS mm).
    efa : dict
        ``harmonics``, ``power_fraction``, ``perimeter_mm``.
    surface : BezierSurface or BSplineSurface
        The fitted (or edited) surface, normals away from the resected side.
    tumours : tuple of int or None
        The (0-based) tumours this resection is meant to remove; None: every tumour
        (a plan with one resection made the way of liverplan 0.1).
    name : str
    p_internal, p_external : (3,) ndarray or None
        Reference points (sphere and auto methods), LPS mm.
    curve_points : (k, 3) ndarray or None
        Control points of the drawn curve.
    surface_mesh : vtkPolyData or None
        The evaluated mesh (skirt included) with ``DistanceToTumour_mm``; None until
        evaluated.
    planning_warnings : tuple of str
    proposal : Proposal or None
        The automatic proposal (:class:`liverplan.planning.proposal.Proposal`) of an "auto"
        resection, with its trade-off table; not saved in plan files.
    """

    method: str
    parameters: Any
    contour_points: np.ndarray
    efa: dict
    surface: Any
    tumours: tuple[int, ...] | None = None
    name: str = ""
    p_internal: np.ndarray | None = None
    p_external: np.ndarray | None = None
    curve_points: np.ndarray | None = None
    surface_mesh: vtkPolyData | None = None
    planning_warnings: tuple = ()
    proposal: Any = None

    def __post_init__(self) -> None:
        if self.method not in RESECTION_METHODS:
            raise InputError(f"resection method must be one of {RESECTION_METHODS}, got {self.method!r}")
        if self.tumours is not None:
            object.__setattr__(self, "tumours", _tumour_tuple(self.tumours, "tumours"))

    @property
    def fit(self) -> dict[str, float | None]:
        """Fit statistics of the surface: ``fit_rms_mm``, ``fit_max_mm`` (None once edited)."""
        return {key: getattr(self.surface, key, None) for key in ("fit_rms_mm", "fit_max_mm")}

    def with_control_point(self, i: int, j: int, position) -> Resection:
        """This resection with control point (i, j) of its surface moved (mesh cleared)."""
        return replace(self, surface=self.surface.with_control_point(i, j, position), surface_mesh=None)


def _tumour_tuple(values, where: str) -> tuple[int, ...]:
    if isinstance(values, (int, np.integer)) and not isinstance(values, bool):
        values = (values,)
    if not isinstance(values, (list, tuple, np.ndarray)) or len(values) == 0 or len(values) > 1000:
        raise InputError(f"{where}: expected a non-empty list of tumour indices (0, 1, ...), got {values!r}")
    result = []
    for value in values:
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 0 <= value < 100_000:
            raise InputError(f"{where}: tumour indices are integers from 0, got {value!r}")
        result.append(int(value))
    if len(set(result)) != len(result):
        raise InputError(f"{where}: a tumour is listed twice: {result}")
    return tuple(result)


def _from_numbers(values, where: str) -> tuple[int, ...]:
    """0-based indices of tumour numbers counted from 1 (what people type), checked."""
    if isinstance(values, (int, float)) and not isinstance(values, bool):
        values = [values]
    if not isinstance(values, (list, tuple)) or not values:
        raise InputError(f"{where}: expected a non-empty list of tumour numbers (1, 2, ...), got {values!r}")
    for value in values:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or value != int(value) or value < 1:
            raise InputError(f"{where}: tumours are numbered from 1 (as liverplan info lists them), got {value!r}")
    return _tumour_tuple([int(v) - 1 for v in values], where)


def _numbers(text: str, where: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise InputError(f"{where}: expected numbers separated by commas, got {text!r}") from None
    if not np.all(np.isfinite(values)):
        raise InputError(f"{where}: expected finite numbers, got {text!r}")
    return values


def parse_resection(text: str, *, read_curve=None) -> dict[str, Any]:
    """A specification from the command line's ``--resection`` text.

    Forms: ``sphere:pi=X,Y,Z;pe=X,Y,Z[;tumours=1,2][;name=N]``, ``curve:FILE[;tumours=...]``
    (FILE: a markups or text file of control points, read by ``read_curve(path)``) and
    ``auto:tumours=1,2``. Tumours are numbered from 1 (as ``liverplan info`` lists them);
    the returned specification holds 0-based indices.
    """
    method, _, rest = str(text).partition(":")
    method = method.strip().lower()
    if method not in RESECTION_METHODS:
        raise InputError(
            f"--resection {text!r}: start with sphere:, curve: or auto: (e.g. sphere:pi=X,Y,Z;pe=X,Y,Z;tumours=1)"
        )
    spec: dict[str, Any] = {"method": method}
    parts = [p.strip() for p in rest.split(";") if p.strip()]
    if method == "curve":
        if not parts or parts[0].startswith(("tumours=", "tumors=", "name=")):
            raise InputError(f"--resection {text!r}: give the curve file first: curve:FILE;tumours=1")
        path = parts.pop(0)
        if read_curve is None:
            raise InputError("curve resections need a curve reader")
        spec["control_points"] = np.asarray(read_curve(Path(path)), dtype=np.float64)
    for part in parts:
        key, equals, value = part.partition("=")
        key = key.strip().lower()
        if not equals:
            raise InputError(f"--resection {text!r}: expected key=value, got {part!r}")
        if key in ("pi", "pe") and method == "sphere":
            point = _numbers(value, f"--resection {key}")
            if len(point) != 3:
                raise InputError(f"--resection {key}: expected X,Y,Z, got {value!r}")
            spec["p_internal" if key == "pi" else "p_external"] = np.array(point)
        elif key in ("tumours", "tumors"):
            numbers = _numbers(value, "--resection tumours")
            if any(v != int(v) for v in numbers):
                raise InputError(f"--resection tumours: expected tumour numbers (1, 2, ...), got {value!r}")
            spec["tumours"] = _from_numbers(numbers, "--resection tumours")
        elif key == "name":
            spec["name"] = value.strip()[:200]
        else:
            raise InputError(f"--resection {text!r}: unknown key {key!r} (pi, pe, tumours, name)")
    if method == "sphere" and ("p_internal" in spec) != ("p_external" in spec):
        raise InputError(f"--resection {text!r}: give both pi= and pe=")
    if method == "sphere" and "p_internal" not in spec:
        raise InputError(f"--resection {text!r}: a sphere needs pi= and pe= (or use auto:tumours=...)")
    return spec


def read_plan_spec(path) -> list[dict[str, Any]]:
    """The resections of a plan-spec JSON file: ``{"resections": [spec, ...]}`` (docs/plan-format.md)."""
    from .planreader import load_json_text

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: plan spec not found")
    if path.stat().st_size > _MAX_SPEC_BYTES:
        raise InputError(f"{path}: the plan spec is larger than {_MAX_SPEC_BYTES} bytes")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a UTF-8 text file") from None
    data = load_json_text(text, source=str(path))
    if not isinstance(data, dict) or not isinstance(data.get("resections"), list) or not data["resections"]:
        raise InputError(f'{path}: expected {{"resections": [{{"method": "sphere", ...}}, ...]}}')
    unknown = set(data) - {"resections", "format"}
    if unknown:
        raise InputError(f"{path}: unknown fields {sorted(unknown)}")
    specs = []
    for number, item in enumerate(data["resections"]):
        where = f"{path}: resections[{number}]"
        if not isinstance(item, dict):
            raise InputError(f"{where}: expected an object")
        spec = dict(item)
        if spec.get("method") not in RESECTION_METHODS:
            raise InputError(f"{where}.method: one of {RESECTION_METHODS}, got {spec.get('method')!r}")
        for key in ("p_internal", "p_external", "control_points"):
            if spec.get(key) is not None:
                spec[key] = _spec_points(spec[key], f"{where}.{key}", single=key != "control_points")
        if spec.get("tumours") is not None:
            spec["tumours"] = _from_numbers(spec["tumours"], f"{where}.tumours")
        if not isinstance(spec.get("name", ""), str):
            raise InputError(f"{where}.name: expected a string")
        specs.append(spec)
    return specs


def _spec_points(value, where: str, *, single: bool) -> np.ndarray:
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        raise InputError(f"{where}: expected numbers") from None
    shape_ok = array.shape == (3,) if single else (array.ndim == 2 and array.shape[1] == 3 and 3 <= len(array) <= 10_000)
    if not shape_ok or not np.all(np.isfinite(array)):
        raise InputError(f"{where}: expected {'[x, y, z]' if single else 'a list of 3 to 10000 [x, y, z] points'}")
    return array


def default_tumours(spec: dict, case, count: int) -> tuple[int, ...]:
    """The tumours of a specification; a sphere without ``tumours`` takes those whose
    centre lies inside it."""
    from ..kernels.geometry import centre_of_mass

    if spec.get("tumours") is not None:
        tumours = _tumour_tuple(spec["tumours"], "tumours")
        outside = [t for t in tumours if t >= len(case.tumours)]
        if outside:
            raise InputError(
                f"resection {count + 1}: tumour {outside[0] + 1} does not exist (the case has "
                f"{len(case.tumours)} tumour(s), numbered 1 to {len(case.tumours)})"
            )
        return tumours
    if spec.get("method") == "sphere" and spec.get("p_internal") is not None:
        centre = np.asarray(spec["p_external"], dtype=np.float64)
        radius = float(np.linalg.norm(np.asarray(spec["p_internal"], dtype=np.float64) - centre))
        inside = tuple(i for i, t in enumerate(case.tumours) if np.linalg.norm(centre_of_mass(t) - centre) < radius)
        if inside:
            return inside
    raise InputError(
        f"resection {count + 1} ({spec.get('method')}): say which tumours it removes (tumours=1,2: numbered "
        "from 1 in the case's order, as liverplan info lists them; 0-based indices in Python's tumours=)"
    )


def evaluate_resections(resections, meshes, case, label, parameters, timer) -> dict[str, Any]:
    """Volumetry (one labelling), margins and vessel contacts of several resections.

    Parameters
    ----------
    resections : sequence of Resection
    meshes : sequence of vtkPolyData
        Each resection's surface mesh with its skirt.
    case : Case
    label : SimpleITK.Image
        The case's label image at the plan's spacing.
    parameters : PlanParameters
        The first resection's (margin threshold).
    timer : object with ``run(name, weight, function, *args)``

    Returns
    -------
    dict of the plan's result fields: ``volumes``, ``volumetry``, ``margins``,
    ``vessel_contacts``, ``evaluation_warnings``, ``resection_results``, ``findings``,
    ``tumour_resections``, ``meshes`` (with the margin map).
    """
    from ..kernels.distance import evaluating

    with evaluating():
        return _evaluate_resections(resections, meshes, case, label, parameters, timer)


def _evaluate_resections(resections, meshes, case, label, parameters, timer) -> dict[str, Any]:
    from ..stages import margins as margin_stage
    from ..stages.multivolumetry import multi_resection_volumes

    count = len(case.tumours)
    targets = [r.tumours if r.tumours is not None else tuple(range(count)) for r in resections]
    volumetry = timer.run(
        "volumetry", 0.2, multi_resection_volumes, label, meshes, targets=targets, tumours=case.tumours
    )
    threshold = parameters.margin_threshold_mm
    inside = [timer.run("clip to liver", 0.03 / len(meshes), margin_stage.in_liver_part, m, case.liver) for m in meshes]
    table = [
        timer.run("margins", 0.07 / len(meshes), margin_stage.safety_margins, part, case.tumours, threshold_mm=threshold)
        for part in inside
    ]
    findings = list(volumetry.findings)
    margins = []
    for tumour in range(count):
        row = [table[r][tumour] for r in range(len(meshes))]
        owner = volumetry.tumour_resections[tumour]
        chosen = row[owner] if owner is not None else min(row, key=lambda m: m.min_mm)
        for number, margin in enumerate(row):
            if margin.cuts_tumour and number != owner:
                findings.append(f"the surface of resection {number + 1} cuts tumour {tumour + 1}")
                chosen = margin if not chosen.cuts_tumour else chosen
        margins.append(chosen)
    maps = [
        timer.run(
            "margin map", 0.02 / len(meshes), margin_stage.margin_map, m, case.tumours, threshold_mm=threshold,
            exact_within_mm=threshold + margin_stage.MAP_EXACT_BEYOND_THRESHOLD_MM, exact_below_mm=threshold,
        )
        for m in meshes
    ]
    contacts = [timer.run("vessel contacts", 0.03 / len(meshes), margin_stage.vessel_contacts, p, case.vessels) for p in inside]
    timer.done()
    voxel_ml = volumetry.total_ml / volumetry.total_voxels
    results = tuple(
        {
            "name": resection.name,
            "resected_ml": float(volumetry.resection_ml[r]),
            "resected_voxels": int(volumetry.resection_voxels[r]),
            "exclusive_ml": float(volumetry.exclusive_voxels[r] * voxel_ml),
            "tumours_removed": [t for t in range(count) if volumetry.tumour_resections[t] == r],
            "margins_mm": [float(m.min_mm) for m in table[r]],
            "cuts_tumours": [t for t in range(count) if table[r][t].cuts_tumour],
            "vessel_contacts": len(contacts[r]),
        }
        for r, resection in enumerate(resections)
    )
    volumes = volumetry.volumes()
    findings = list(dict.fromkeys(findings))
    return {
        "meshes": maps,
        "volumes": volumes,
        "volumetry": volumetry,
        "margins": tuple(margins),
        "vessel_contacts": tuple(c for group in contacts for c in group),
        "evaluation_warnings": tuple(dict.fromkeys(tuple(volumetry.warnings) + tuple(findings))),
        "resection_results": results,
        "findings": tuple(findings),
        "tumour_resections": tuple(volumetry.tumour_resections),
    }


def spec_keywords(spec: dict) -> dict[str, Any]:
    """The :func:`~liverplan.planning.planner.plan_resection` keywords of one specification."""
    keywords = {k: v for k, v in spec.items() if k not in SPEC_KEYS}
    method = spec.get("method", "sphere")
    if method == "curve":
        if spec.get("control_points") is None:
            raise InputError("a curve resection needs control_points (the closed curve drawn on the liver)")
        keywords.update(method="curve", control_points=spec["control_points"])
    elif method == "sphere":
        keywords.update(method="sphere", p_internal=spec.get("p_internal"), p_external=spec.get("p_external"))
    else:
        keywords.update(method="sphere")
    return keywords



def evaluate_several(plan, case, timer, *, mesh, skirt_sphere) -> dict[str, Any]:
    """The result fields of a plan with several resections (:meth:`ResectionPlan.reevaluate`).

    ``mesh(surface, parameters, sphere, pole, contour)`` builds a resection's mesh with its
    skirt, ``skirt_sphere(p_internal, p_external, parameters)`` the sphere it follows.
    """
    resections = plan.resections
    for number, resection in enumerate(resections):
        missing = [t for t in resection.tumours or () if t >= len(case.tumours)]
        if missing:
            raise InputError(
                f"resection {number + 1} removes tumour {missing[0] + 1}, but the case has {len(case.tumours)} "
                "tumour(s): is this the case the plan was made on?"
            )
    meshes = [
        timer.run(
            "mesh", 0.05 / len(resections), mesh, r.surface, r.parameters,
            skirt_sphere(r.p_internal, r.p_external, r.parameters), r.p_internal, r.contour_points,
        )
        for r in resections
    ]
    label = timer.run("labelmap", 0.1, case.labelmap, plan.parameters.spacing_mm)
    results = evaluate_resections(resections, meshes, case, label, plan.parameters, timer)
    meshes = results.pop("meshes")
    results["surface_mesh"] = meshes[0]
    results["further_resections"] = tuple(replace(r, surface_mesh=m) for r, m in zip(plan.further_resections, meshes[1:]))
    return results


def plan_several(case, specs, *, plan_one, automatic, common: dict, progress=None) -> list[Resection]:
    """The resections of a list of specifications (planning stages only, no evaluation).

    ``plan_one(case, **keywords)`` plans one surface (no evaluation) on a case holding only
    the resection's tumours; ``automatic(case, keywords, whole=..., tumours=...)`` does so
    for an "auto" resection, given the whole case (the proposal must keep clear of the
    other tumours) and the resection's tumours in it.
    Plan-wide parameters (``spacing_mm``, ``margin_threshold_mm``) cannot differ per
    resection.
    """
    from ..stages.multivolumetry import MAX_RESECTIONS

    specs = list(specs)
    if not 1 <= len(specs) <= MAX_RESECTIONS:
        raise InputError(f"a plan has 1 to {MAX_RESECTIONS} resections, got {len(specs)}")
    if not case.tumours:
        raise InputError(f"case {case.name!r} has no tumour: a resection plan needs at least one tumour")
    resections = []
    for number, spec in enumerate(specs):
        if not isinstance(spec, dict):
            raise InputError(f"resection {number + 1}: expected a dict specification, got {type(spec).__name__}")
        spec = {"method": "sphere", **spec}
        unknown = set(spec) - set(SPEC_KEYS) - set(common)
        plan_wide = {"spacing_mm", "margin_threshold_mm", "progress"} & set(spec)
        if unknown or plan_wide:
            raise InputError(
                f"resection {number + 1}: {'unknown keys' if unknown else 'plan-wide parameters'} "
                f"{sorted(unknown or plan_wide)} (per resection: {', '.join(SPEC_KEYS)} and the surface parameters)"
            )
        if spec["method"] not in RESECTION_METHODS:
            raise InputError(f"resection {number + 1}: method must be one of {RESECTION_METHODS}, got {spec['method']!r}")
        targets = default_tumours(spec, case, number)
        own = replace(case, tumours=[case.tumours[t] for t in targets], sources={})
        keywords = {**common, **spec_keywords(spec)}
        if progress is not None:
            progress(0.5 * number / len(specs), f"resection {number + 1}")
        if spec["method"] == "auto":
            one = automatic(own, keywords, whole=case, tumours=targets)
        else:
            one = plan_one(own, **keywords)
        resections.append(
            Resection(
                method=spec["method"], parameters=one.parameters, contour_points=one.contour_points, efa=one.efa,
                surface=one.surface, tumours=targets, name=str(spec.get("name") or f"resection {number + 1}"),
                p_internal=one.p_internal, p_external=one.p_external, curve_points=one.curve_points,
                planning_warnings=one.planning_warnings, proposal=getattr(one, "proposal", None),
            )
        )
    return resections


def plan_from_document(document: dict, *, plan_class, parameters_class):
    """A plan (``plan_class``: ResectionPlan) from :mod:`liverplan.planning.planreader`'s validated document."""
    source = document["source"]
    resections = []
    for number, item in enumerate(document["resections"]):
        where = f"{source}: resections[{number}]"
        try:
            parameters = parameters_class.from_dict(item["parameters"])
            resection = Resection(
                method=item["method"], parameters=parameters, contour_points=item["contour_points"], efa=item["efa"],
                surface=item["surface"], tumours=item["tumours"], name=item["name"], p_internal=item["p_internal"],
                p_external=item["p_external"], curve_points=item["curve_points"],
                planning_warnings=item["planning_warnings"],
            )
        except InputError as exc:
            raise InputError(f"{where}: {exc}") from None
        resections.append(resection)
    results = document["results"] or {}
    return plan_class.from_resections(
        document["case_name"], resections, inputs=document["inputs"], version=document["version"],
        volumes=results.get("volumes"), margins=results.get("margins", ()),
        vessel_contacts=results.get("vessel_contacts", ()), resection_results=results.get("resections", ()),
        findings=results.get("findings", ()), tumour_resections=results.get("tumour_resections", ()),
        evaluation_warnings=document["evaluation_warnings"], timings=document["timings"],
    )
