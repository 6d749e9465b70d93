"""End-to-end planning: :func:`plan_resection` and the :class:`ResectionPlan` it returns.

Stages (METHOD.md 1-6): contour -> EFA -> filling -> fit -> mesh -> volumetry -> margins
-> vessel contacts. The plan keeps every parameter, the inputs' identity, the surface (the
surgeon edits its control net: :meth:`ResectionPlan.with_control_point`, then
:meth:`ResectionPlan.reevaluate` re-runs mesh, volumetry and margins without re-fitting),
the results, warnings and per-stage timings. The JSON file format is in
``docs/plan-format.md`` (:mod:`liverplan.planning.planfile` writes it,
:mod:`liverplan.planning.planreader` reads it).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np
import vtk

from .. import __version__
from ..cases.case import Case
from ..errors import InputError, InvalidPlanError, TumourCutError
from . import planfile, planreader
from .resections import Resection, evaluate_several, plan_from_document

__all__ = ["PlanParameters", "ResectionPlan", "Resection", "plan_placed", "Progress", "designed_margin_warnings"]

log = logging.getLogger(__name__)

#: progress(fraction in [0, 1], message)
Progress = Callable[[float, str], None]

SURFACE_TYPES = ("bezier", "bspline", "nurbs")
METHODS = ("sphere", "curve")


@dataclass(frozen=True)
class PlanParameters:
    """Every parameter of a plan (the defaults are the method paper's where it gives them).

    Attributes
    ----------
    method : "sphere" or "curve"
        Spherical contour from two reference points (METHOD.md 1a) or a closed curve drawn
        on the liver (1b).
    contour_mode : "cut" or "band"
        Exact sphere-mesh intersection, or the paper's band of vertices (thickness_mm).
    band_thickness_mm : float or None
    view_up, view_direction : (3,) floats
        Camera used to place the reference points when they are not given (LPS).
    contour_points : int
        Points of the smoothed, equidistant contour.
    power : float
        Fraction of the EFA power kept (METHOD.md 2).
    grid : (int, int)
        Size of the filled grid fitted by the surface.
    conform_to_sphere : bool
        Project the grid's interior onto the extraction sphere (sphere method only).
    surface : "bezier", "bspline" or "nurbs"
    degree : (int, int)
    n_control : (int, int) or None
        Control points per direction of B-spline / NURBS surfaces (default (6, 6)).
    mesh_resolution : (int, int)
        Samples of the surface mesh used for display, volumetry and margins.
    extension_mm : float
        The surface mesh goes on this far past its edge (:mod:`liverplan.stages.extension`), so a
        fitted edge that falls short of the liver boundary still separates the liver.
        :func:`plan_resection` raises it to twice the fit's largest deviation and stores
        the distance used.
    spacing_mm : float or None
        Voxel size when the liver is voxelised from its mesh (None: the case's labelmap,
        else 1 mm).
    margin_threshold_mm : float
        Safety margin below which the surface is flagged (red in the margin map).
    """

    method: str = "sphere"
    contour_mode: str = "cut"
    band_thickness_mm: float | None = None
    view_up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    view_direction: tuple[float, float, float] = (0.0, 1.0, 0.0)
    contour_points: int = 100
    power: float = 0.9999
    grid: tuple[int, int] = (50, 50)
    conform_to_sphere: bool = True
    surface: str = "bezier"
    degree: tuple[int, int] = (3, 3)
    n_control: tuple[int, int] | None = None
    mesh_resolution: tuple[int, int] = (200, 200)
    extension_mm: float = 15.0
    spacing_mm: float | None = None
    margin_threshold_mm: float = 10.0

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise InputError(f"method must be one of {METHODS}, got {self.method!r}")
        if self.surface not in SURFACE_TYPES:
            raise InputError(f"surface must be one of {SURFACE_TYPES}, got {self.surface!r}")
        if self.contour_mode not in ("cut", "band"):
            raise InputError(f"contour_mode must be 'cut' or 'band', got {self.contour_mode!r}")
        if not 0.0 < float(self.power) <= 1.0:
            raise InputError(f"power must be in (0, 1], got {self.power}")
        if int(self.contour_points) < 8:
            raise InputError(f"contour_points must be at least 8, got {self.contour_points}")
        if self.margin_threshold_mm < 0:
            raise InputError("margin_threshold_mm must not be negative")
        if not 0 <= float(self.extension_mm) < 1000:
            raise InputError(f"extension_mm must be between 0 and 1000 mm, got {self.extension_mm}")
        if self.spacing_mm is not None and not float(self.spacing_mm) > 0:
            raise InputError(f"spacing_mm must be positive, got {self.spacing_mm}")
        for name in ("grid", "degree", "mesh_resolution") + (("n_control",) if self.n_control else ()):
            value = tuple(int(v) for v in getattr(self, name))
            if len(value) != 2 or min(value) < 1:
                raise InputError(f"{name} must be two positive integers, got {getattr(self, name)!r}")
            object.__setattr__(self, name, value)
        for name in ("view_up", "view_direction"):
            value = tuple(float(v) for v in getattr(self, name))
            if len(value) != 3 or not np.all(np.isfinite(value)) or np.linalg.norm(value) == 0:
                raise InputError(f"{name} must be a non-zero 3D vector, got {getattr(self, name)!r}")
            object.__setattr__(self, name, value)

    def to_dict(self) -> dict[str, Any]:
        return {key: (list(value) if isinstance(value, tuple) else value) for key, value in asdict(self).items()}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PlanParameters:
        """Parameters from a plan file's JSON object; :class:`InputError` names the field
        whose type, length or range is wrong (docs/plan-format.md)."""
        if not isinstance(data, dict):
            raise InputError("parameters: expected an object")
        known = {f for f in cls.__dataclass_fields__}
        unknown = set(data) - known
        if unknown:
            raise InputError(f"unknown plan parameters: {', '.join(sorted(map(str, unknown))[:10])}")
        values = {key: planreader.parameter_value(key, value, cls.__dataclass_fields__[key].type) for key, value in data.items()}
        try:
            return cls(**values)
        except (TypeError, ValueError, OverflowError) as exc:
            raise InputError(f"parameters: {exc}") from None


@dataclass(frozen=True, eq=False)
class ResectionPlan:
    """A resection plan: inputs, parameters, geometry and results.

    Attributes
    ----------
    case_name : str
    inputs : dict of str -> {"path": str, "sha256": str}
        Identity of the input files (empty for phantoms built in memory).
    parameters : PlanParameters
    p_internal, p_external : (3,) ndarray or None
        Reference points (sphere method), LPS mm.
    curve_points : (k, 3) ndarray or None
        Control points of the drawn curve (curve method).
    contour_points : (m, 3) ndarray
        The smoothed contour, equidistant in arc length, closed (first point not repeated).
    efa : dict
        ``harmonics``, ``power_fraction``, ``perimeter_mm`` of the contour's EFA.
    surface : BezierSurface or BSplineSurface
        Oriented so its normals point away from the tumour (resected) side.
    surface_mesh : vtkPolyData or None
        The evaluated surface with point array ``DistanceToTumour_mm``; None until evaluated.
    volumes : dict or None
        ``resected_ml``, ``remnant_ml``, ``total_ml``, ``remnant_percent``, ``tumour_ml``,
        ``barrier_voxels``, ``spacing_mm``; None until evaluated.
    volumetry : Volumetry or None
        The full volumetry (with masks) of the last evaluation in this process; not saved.
    margins : tuple of Margin
    vessel_contacts : tuple of VesselContact
    planning_warnings, evaluation_warnings : tuple of str
        Warnings of the contour-to-surface stages, and of the last evaluation (volumetry,
        margins); :attr:`warnings` joins them.
    timings : dict of str -> float
        Seconds per stage of the last computation.
    version : str
        liverplan version that made the plan.
    resection_method, resection_tumours, resection_name :
        The first resection's method ("sphere", "curve", "auto"; None: ``parameters.method``),
        target tumours (0-based; None: every tumour) and name.
    further_resections : tuple of Resection
        The resections after the first (whose fields are the ones above); the
        :attr:`resections` property lists them all, in order.
    resection_results : tuple of dict
        Per resection of a plan with several (see :attr:`resection_volumes`); () else.
    findings : tuple of str
        What makes a plan with several resections invalid (a tumour left in the remnant, a
        resection that removes nothing, a surface through a tumour); :meth:`check_valid`.
    tumour_resections : tuple of (int or None)
        Per tumour, the resection that removes it (plans with several resections).
    """

    case_name: str
    parameters: PlanParameters
    contour_points: np.ndarray
    efa: dict
    surface: Any
    inputs: dict = field(default_factory=dict)
    p_internal: np.ndarray | None = None
    p_external: np.ndarray | None = None
    curve_points: np.ndarray | None = None
    surface_mesh: vtk.vtkPolyData | None = None
    volumes: dict | None = None
    volumetry: Any = None
    margins: tuple = ()
    vessel_contacts: tuple = ()
    planning_warnings: tuple = ()
    evaluation_warnings: tuple = ()
    timings: dict = field(default_factory=dict)
    version: str = __version__
    resection_method: str | None = None
    resection_tumours: tuple | None = None
    resection_name: str = ""
    further_resections: tuple = ()
    resection_results: tuple = ()
    findings: tuple = ()
    tumour_resections: tuple = ()
    #: The automatic proposal (liverplan.planning.proposal.Proposal) this plan came from, or None;
    #: its trade-off table is in the summary's "proposal" entry. Not saved in plan files.
    proposal: Any = None

    @property
    def warnings(self) -> tuple[str, ...]:
        further = tuple(
            f"{r.name or f'resection {n + 2}'}: {w}" for n, r in enumerate(self.further_resections) for w in r.planning_warnings
        )
        return tuple(self.planning_warnings) + further + tuple(self.evaluation_warnings)

    @property
    def resections(self) -> tuple[Resection, ...]:
        """Every resection, in order; the first is made of this plan's own fields."""
        first = Resection(
            method=self.resection_method or self.parameters.method, parameters=self.parameters,
            contour_points=self.contour_points, efa=self.efa, surface=self.surface, tumours=self.resection_tumours,
            name=self.resection_name, p_internal=self.p_internal, p_external=self.p_external,
            curve_points=self.curve_points, surface_mesh=self.surface_mesh, planning_warnings=self.planning_warnings,
            proposal=self.proposal,
        )
        return (first, *self.further_resections)

    @property
    def several(self) -> bool:
        """True when the plan is evaluated with :func:`~liverplan.stages.multivolumetry.multi_resection_volumes`:
        several resections, or one meant for some of the tumours only."""
        return bool(self.further_resections) or self.resection_tumours is not None

    @property
    def resection_volumes(self) -> tuple[dict, ...]:
        """Per resection: ``name``, ``resected_ml``, ``resected_voxels``, ``exclusive_ml``,
        ``tumours_removed``, ``margins_mm`` (its surface to every tumour), ``cuts_tumours``,
        ``vessel_contacts`` (count); () until evaluated."""
        if self.resection_results or not self.evaluated:
            return tuple(self.resection_results)
        return ({
            "name": self.resection_name, "resected_ml": self.volumes["resected_ml"],
            "resected_voxels": getattr(self.volumetry, "resected_voxels", None),
            "exclusive_ml": self.volumes["resected_ml"],
            "tumours_removed": [m.tumour_index for m in self.margins if not m.cuts_tumour],
            "margins_mm": [float(m.min_mm) for m in self.margins],
            "cuts_tumours": [m.tumour_index for m in self.margins if m.cuts_tumour],
            "vessel_contacts": len(self.vessel_contacts),
        },)

    @classmethod
    def from_resections(cls, case_name: str, resections, **fields) -> ResectionPlan:
        """A plan of an ordered sequence of :class:`Resection` (at least one)."""
        resections = tuple(resections)
        if not resections or not all(isinstance(r, Resection) for r in resections):
            raise InputError("a plan needs at least one Resection")
        first = resections[0]
        return cls(
            case_name=case_name, parameters=first.parameters, contour_points=first.contour_points, efa=first.efa,
            surface=first.surface, p_internal=first.p_internal, p_external=first.p_external,
            curve_points=first.curve_points, surface_mesh=first.surface_mesh, planning_warnings=first.planning_warnings,
            resection_method=first.method, resection_tumours=first.tumours, resection_name=first.name,
            further_resections=resections[1:], **{"proposal": first.proposal, **fields},
        )

    def with_resection(self, index: int, resection: Resection) -> ResectionPlan:
        """A new plan with resection ``index`` replaced (results cleared: :meth:`reevaluate`)."""
        resections = list(self.resections)
        if not -len(resections) <= index < len(resections):
            raise InputError(f"the plan has {len(resections)} resection(s): no resection {index}")
        resections[index] = replace(resection, surface_mesh=None)
        return ResectionPlan.from_resections(
            self.case_name, [replace(r, surface_mesh=None) for r in resections], inputs=self.inputs,
            version=self.version,
        )

    @property
    def evaluated(self) -> bool:
        """True when the results belong to the current surface."""
        return self.volumes is not None

    def with_control_point(self, i: int, j: int, position, *, resection: int = 0) -> ResectionPlan:
        """The surgeon's edit: a new plan whose surface has control point (i, j) moved.

        ``resection`` picks the resection of a plan with several. The results are cleared
        (they belonged to the old surface): call :meth:`reevaluate` to recompute them.
        """
        if resection:
            return self.with_resection(resection, self.resections[resection].with_control_point(i, j, position))
        surface = self.surface.with_control_point(i, j, position)
        return replace(
            self, surface=surface, surface_mesh=None, volumes=None, volumetry=None, margins=(),
            vessel_contacts=(), evaluation_warnings=(), timings={}, resection_results=(), findings=(),
            tumour_resections=(), further_resections=tuple(replace(r, surface_mesh=None) for r in self.further_resections),
        )

    def reevaluate(self, case: Case, *, progress: Progress | None = None) -> ResectionPlan:
        """Re-run mesh, volumetry, margins and vessel contacts on the current surface."""
        timer = _StageTimer(progress)
        if self.several:
            results = evaluate_several(self, case, timer, mesh=_surface_mesh, skirt_sphere=_extension_sphere)
        else:
            sphere = _extension_sphere(self.p_internal, self.p_external, self.parameters)
            results = _evaluate(self.surface, case, self.parameters, timer, sphere, self.p_internal, self.contour_points)
        changed = planfile.changed_inputs(self.inputs, case)
        if changed:
            results["evaluation_warnings"] += (f"{_CASE_CHANGED}: {', '.join(changed)}",)
        return replace(self, **results, timings=timer.timings)

    def check_valid(self) -> ResectionPlan:
        """Raise :class:`TumourCutError` when the surface passes through a tumour.

        The plan itself keeps such a result (flagged: negative margin, ``cuts_tumour``) so
        that the surgeon can see and move the surface; callers that report numbers (the
        command line, batch runs) call this first. Returns the plan.
        """
        cut = [index + 1 for index, margin in enumerate(self.margins) if margin.cuts_tumour]
        if self.findings and not cut:
            raise InvalidPlanError("; ".join(self.findings))
        if cut:
            depth = max(-float(self.margins[i - 1].min_mm) for i in cut)
            raise TumourCutError(
                f"the resection surface passes through tumour {', '.join(map(str, cut))} (up to {depth:.1f} mm deep): "
                "move the reference points (or the control points) so the whole tumour lies on one side"
            )
        return self

    def summary(self) -> dict[str, Any]:
        """The plan's numbers as plain JSON types (for tables, reports and ``--json``)."""
        summary = planfile.plan_summary(self)
        # Tumours named for people are numbered from 1 (docs/plan-format.md): each margin
        # gets its "tumour" number next to the 0-based "tumour_index".
        for margin in summary["margins"]:
            if isinstance(margin.get("tumour_index"), int):
                margin["tumour"] = margin["tumour_index"] + 1
        for entry in summary["resections"]:
            for key in ("tumours", "tumours_removed", "cuts_tumours"):
                if entry.get(key) is not None:
                    entry[key] = [int(t) + 1 for t in entry[key]]
        # The automatic proposal of each resection, with its trade-off table; a plan of one
        # resection also has it at the top level.
        for entry, resection in zip(summary["resections"], self.resections):
            if resection.proposal is not None:
                entry["proposal"] = resection.proposal.summary()
        if self.proposal is not None and not self.further_resections:
            summary["proposal"] = self.proposal.summary()
        return summary

    def to_json(self, path) -> None:
        """Write the plan file (docs/plan-format.md, schema 2), atomically."""
        planfile.write_plan(self, path)

    def to_json_string(self) -> str:
        return planfile.plan_to_json_string(self)

    @classmethod
    def from_json(cls, path) -> ResectionPlan:
        """Read and validate a plan file (schema 1 or 2); :class:`InputError` names the field."""
        return plan_from_document(planreader.read_plan_document(path), plan_class=cls, parameters_class=PlanParameters)

    @classmethod
    def from_json_string(cls, text: str, *, source: str = "plan") -> ResectionPlan:
        document = planreader.plan_document_from_json_string(text, source=source)
        return plan_from_document(document, plan_class=cls, parameters_class=PlanParameters)


_CASE_CHANGED = "the case files differ from those the plan was made on"


class _StageTimer:
    """Times stages and reports progress; fractions are spread over the stages."""

    def __init__(self, progress: Progress | None) -> None:
        self.progress = progress
        self.timings: dict[str, float] = {}
        self.fraction = 0.0

    def run(self, name: str, weight: float, function: Callable, *args, **kwargs):
        if self.progress is not None:
            self.progress(self.fraction, name)
        start = time.perf_counter()
        result = function(*args, **kwargs)
        self.timings[name] = time.perf_counter() - start
        self.fraction = min(1.0, self.fraction + weight)
        log.debug("%s: %.1f ms", name, self.timings[name] * 1000)
        return result

    def done(self) -> None:
        if self.progress is not None:
            self.progress(1.0, "done")


def _tumour_point(case: Case) -> np.ndarray:
    from ..kernels.geometry import centre_of_mass

    if not case.tumours:
        raise InputError(f"case {case.name!r} has no tumour: a resection plan needs at least one tumour")
    return np.mean([centre_of_mass(t) for t in case.tumours], axis=0)


def _deepen_for_margin(p_internal, p_external, case: Case, margin_mm: float) -> tuple[np.ndarray, float]:
    """Move P_I along the ray from P_E so that the sphere holds every tumour plus the margin.

    METHOD.md 1a places P_I halfway between the tumour's and the liver's centres of mass,
    which cuts through a large or central tumour; a plan that cuts the tumour is refused,
    so the automatic placement starts from the nearest sphere that keeps the margin.
    Returns the new P_I and how far it moved (0 when the paper's point already does).
    """
    from ..kernels.geometry import points_of

    radius = float(np.linalg.norm(p_internal - p_external))
    needed = max(float(np.linalg.norm(points_of(t) - p_external, axis=1).max()) for t in case.tumours) + margin_mm
    if needed <= radius:
        return p_internal, 0.0
    direction = (p_internal - p_external) / radius
    return p_external + needed * direction, needed - radius


def _fit_surface(grid, parameters: PlanParameters):
    from ..stages import surface as surfaces

    if parameters.surface == "bezier":
        return surfaces.fit_bezier(grid, degree=parameters.degree)
    n_control = parameters.n_control or (6, 6)
    weights = np.ones(n_control) if parameters.surface == "nurbs" else None
    return surfaces.fit_bspline(grid, n_control=n_control, degree=parameters.degree, weights=weights)


def _surface_mesh(surface, parameters: PlanParameters, sphere, pole, contour) -> vtk.vtkPolyData:
    """The surface's mesh with its skirt (:mod:`liverplan.stages.extension`)."""
    from ..stages.extension import extend_grid_mesh

    mesh = surface.mesh(resolution=parameters.mesh_resolution)
    return extend_grid_mesh(
        mesh, parameters.mesh_resolution, parameters.extension_mm, sphere=sphere, pole=pole, contour=contour
    )


def _extension_sphere(p_internal, p_external, parameters: PlanParameters):
    """The extraction sphere the skirt follows (sphere method with conforming), or None."""
    if parameters.method != "sphere" or not parameters.conform_to_sphere or p_internal is None:
        return None
    from ..stages.filling import Sphere

    return Sphere(tuple(float(x) for x in p_external), float(np.linalg.norm(np.asarray(p_internal) - p_external)))


def _evaluate(
    surface, case: Case, parameters: PlanParameters, timer: _StageTimer, sphere=None, pole=None, contour=None
) -> dict[str, Any]:
    """Mesh, volumetry, margins and vessel contacts of a surface (no re-fitting)."""
    from ..stages import labelmaps
    from ..stages import margins as margin_stage
    from ..stages import volumetry as volumetry_stage

    mesh = timer.run("mesh", 0.05, _surface_mesh, surface, parameters, sphere, pole, contour)
    label = timer.run("labelmap", 0.1, labelmaps.case_labelmap, case, parameters.spacing_mm)
    volumetry = timer.run("volumetry", 0.2, volumetry_stage.resection_volumes, label, mesh, tumours=case.tumours)
    # Margins and vessel contacts both measure the part of the surface inside the liver.
    inside = timer.run("clip to liver", 0.03, margin_stage.in_liver_part, mesh, case.liver)
    margins = timer.run(
        "margins", 0.07, margin_stage.safety_margins, inside, case.tumours, threshold_mm=parameters.margin_threshold_mm
    )
    mesh = timer.run(
        "margin map", 0.02, margin_stage.margin_map, mesh, case.tumours, threshold_mm=parameters.margin_threshold_mm,
        exact_within_mm=parameters.margin_threshold_mm + margin_stage.MAP_EXACT_BEYOND_THRESHOLD_MM,
        exact_below_mm=parameters.margin_threshold_mm,
    )
    contacts = timer.run("vessel contacts", 0.03, margin_stage.vessel_contacts, inside, case.vessels)
    timer.done()
    return {
        "surface_mesh": mesh,
        "volumes": volumetry.volumes(),
        "volumetry": volumetry,
        "margins": tuple(margins),
        "vessel_contacts": tuple(contacts),
        "evaluation_warnings": tuple(volumetry.warnings) + case.input_warnings(label),
    }


def plan_placed(
    case: Case,
    *,
    p_internal=None,
    p_external=None,
    control_points=None,
    progress: Progress | None = None,
    name: str = "",
    evaluate: bool = True,
    **parameters,
) -> ResectionPlan:
    """One resection placed by its reference points or drawn curve (METHOD.md 1-6).

    :func:`liverplan.planning.planner.plan_resection` without its automatic placement and
    several resections: a sphere without reference points is placed by the paper's rule
    (METHOD.md 1a). ``parameters`` are the fields of :class:`PlanParameters`; the other
    arguments, the result and the errors are those of ``plan_resection``.
    """
    from ..kernels import efa as fourier
    from ..stages import contour as contours
    from ..stages.filling import Sphere, fill_contour

    unknown = sorted(set(parameters) - set(PlanParameters.__dataclass_fields__))
    if unknown:
        raise InputError(f"unknown plan parameters: {', '.join(unknown)}")
    parameters = PlanParameters(**parameters)
    method = parameters.method
    tumour_point = _tumour_point(case)
    timer = _StageTimer(progress)
    warnings: list[str] = []
    sphere = None
    curve = None
    if method == "sphere":
        if (p_internal is None) != (p_external is None):
            raise InputError("give both reference points (p_internal and p_external) or neither")
        automatic = p_internal is None
        if automatic:
            p_internal, p_external = timer.run(
                "reference points", 0.02, contours.initial_reference_points, case.liver, case.tumours,
                view_up=parameters.view_up, view_direction=parameters.view_direction,
            )
        p_internal = np.asarray(p_internal, dtype=np.float64).reshape(3)
        p_external = np.asarray(p_external, dtype=np.float64).reshape(3)
        if automatic:
            p_internal, moved_mm = _deepen_for_margin(p_internal, p_external, case, parameters.margin_threshold_mm)
            if moved_mm > 0:
                warnings.append(
                    f"the automatic internal point was moved {moved_mm:.1f} mm deeper so that the sphere holds "
                    f"every tumour with the {parameters.margin_threshold_mm:g} mm margin"
                )
        loop = timer.run(
            "contour", 0.1, contours.spherical_contour, case.liver, p_internal, p_external,
            mode=parameters.contour_mode, thickness_mm=parameters.band_thickness_mm, near=tumour_point,
        )
        if parameters.conform_to_sphere:
            sphere = Sphere(tuple(loop.sphere_center), float(loop.sphere_radius_mm))
    else:
        if control_points is None:
            raise InputError("method 'curve' needs control_points: the closed curve drawn on the liver")
        curve = np.asarray(control_points, dtype=np.float64)
        loop = timer.run("contour", 0.1, contours.closed_curve_on_surface, case.liver, curve)
        p_internal = p_external = None
    if getattr(loop, "other_loops", None):
        warnings.append(f"the sphere also cuts the liver in {len(loop.other_loops)} other loop(s); the main one is used")
    fourier_fit = timer.run("efa", 0.05, fourier.fit, loop.points, power=parameters.power)
    smooth = fourier_fit.resample(parameters.contour_points)
    filled = timer.run("filling", 0.05, fill_contour, smooth, shape=parameters.grid, conform=sphere)
    fitted = timer.run("fit", 0.05, _fit_surface, filled, parameters)
    fitted = fitted.orient_towards(tumour_point)
    if parameters.extension_mm > 0:
        # The fitted edge can fall as far short of the contour as the fit's largest
        # deviation: the skirt reaches twice that. The plan keeps the distance it used, so
        # an edit (whose surface has no fit statistics) is measured with the same skirt.
        reach = max(parameters.extension_mm, 2.0 * float(fitted.fit_max_mm))
        parameters = replace(parameters, extension_mm=round(reach, 3))
    sphere_of_cut = _extension_sphere(p_internal, p_external, parameters)
    results = _evaluate(fitted, case, parameters, timer, sphere_of_cut, p_internal, smooth) if evaluate else {}
    plan = ResectionPlan(
        case_name=case.name,
        parameters=parameters,
        contour_points=smooth,
        efa={
            "harmonics": int(fourier_fit.harmonics if np.isscalar(fourier_fit.harmonics) else len(fourier_fit.harmonics)),
            "power_fraction": float(fourier_fit.power_fraction),
            "perimeter_mm": float(fourier_fit.perimeter_mm),
        },
        surface=fitted,
        inputs=planfile.input_identity(case),
        p_internal=p_internal,
        p_external=p_external,
        curve_points=curve,
        planning_warnings=tuple(warnings),
        resection_name=name,
        **results,
        timings=timer.timings,
    )
    if not evaluate:
        return plan
    return replace(plan, planning_warnings=plan.planning_warnings + tuple(designed_margin_warnings(case, plan)))




def _evaluate_resections(case: Case, resections, progress, timings: dict, *, evaluate: bool = True) -> ResectionPlan:
    """The plan of planned resections, evaluated together (every surface a barrier at
    once); the progress bar's second half."""
    plan = ResectionPlan.from_resections(case.name, resections, inputs=planfile.input_identity(case))
    if not evaluate:
        return replace(plan, timings=dict(timings))
    timer = _StageTimer(None if progress is None else lambda f, m: progress(0.5 + 0.5 * f, m))
    results = evaluate_several(plan, case, timer, mesh=_surface_mesh, skirt_sphere=_extension_sphere)
    plan = replace(plan, **results, timings={**timings, **timer.timings})
    losses = tuple(w for w in designed_margin_warnings(case, plan) if w not in plan.evaluation_warnings)
    return replace(plan, evaluation_warnings=tuple(plan.evaluation_warnings) + losses)


#: A plan whose exact margin is this much below its sphere's designed margin is flagged.
MARGIN_LOSS_TOLERANCE_MM = 0.5


#: Words of every warning of :func:`designed_margin_warnings` (the report, which makes its
#: own finer check, leaves those warnings out of its list).
MARGIN_LOSS_PHRASE = "its sphere was designed for"


def designed_margin_warnings(case: Case, plan) -> list[str]:
    """Warnings for tumours whose exact margin is below what their resection's sphere was designed for.

    The designed margin of tumour k is ``R - max_t |t - P_E|`` over its vertices (R =
    ``|P_I - P_E|`` of the resection meant to remove it); the fitted surface approximates
    the sphere, so it can keep less (METHOD.md 8). Sphere resections only; a shortfall
    above :data:`MARGIN_LOSS_TOLERANCE_MM` is reported, whether the points were placed by
    hand or by the proposal. Tumours are named by their number (from 1) in ``case``.
    """
    from ..kernels.geometry import points_of

    if not plan.margins:
        return []
    warnings = []
    several = len(plan.resections) > 1
    for resection in plan.resections:
        if resection.p_internal is None or resection.p_external is None:
            continue
        p_external = np.asarray(resection.p_external, dtype=np.float64)
        radius = float(np.linalg.norm(np.asarray(resection.p_internal) - p_external))
        targets = range(len(plan.margins)) if resection.tumours is None else resection.tumours
        for index in targets:
            if index >= len(plan.margins) or index >= len(case.tumours):
                continue
            margin = plan.margins[index]
            tumour = points_of(case.tumours[margin.tumour_index])
            designed = radius - float(np.max(np.linalg.norm(tumour - p_external, axis=1)))
            if designed > 0 and float(margin.min_mm) < designed - MARGIN_LOSS_TOLERANCE_MM:
                where = f"{resection.name}, " if several and resection.name else ""
                warnings.append(
                    f"{where}tumour {margin.tumour_index + 1}: the fitted surface keeps {float(margin.min_mm):.1f} mm of "
                    f"margin, less than the {designed:.1f} mm {MARGIN_LOSS_PHRASE} (the fit departs from the sphere): "
                    "enlarge the sphere or use a B-spline surface"
                )
    return warnings
