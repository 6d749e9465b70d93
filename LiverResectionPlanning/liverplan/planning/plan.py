"""A resection plan: the :class:`ResectionPlan` object and the plan of placed resections.

:func:`plan_placed` runs the stages of :mod:`liverplan.planning.pipeline` (METHOD.md 1-6:
contour -> EFA -> filling -> fit -> mesh -> volumetry -> margins -> vessel contacts) for one
placed resection and builds its plan; :func:`_evaluate_resections` builds and evaluates the
plan of several; :func:`designed_margin_warnings` compares each sphere's designed margin with
the exact one. The plan keeps every parameter, the inputs' identity, the surface (the
surgeon edits its control net: :meth:`ResectionPlan.with_control_point`, then
:meth:`ResectionPlan.reevaluate` re-runs mesh, volumetry and margins without re-fitting),
the results, warnings and per-stage timings. The JSON file format is in
``docs/plan-format.md`` (:mod:`liverplan.planning.planfile` writes it,
:mod:`liverplan.planning.planreader` reads it).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from vtkmodules.vtkCommonDataModel import vtkPolyData

from .. import __version__
from ..cases.case import Case
from ..errors import InputError, InvalidPlanError, TumourCutError
from . import planfile, planreader
from .pipeline import (
    PlanParameters,
    Progress,
    _deepen_for_margin,
    _evaluate,
    _extension_sphere,
    _fit_surface,
    _StageTimer,
    _surface_mesh,
    _tumour_point,
)
from .resections import Resection, evaluate_several, plan_from_document

__all__ = ["ResectionPlan", "Resection", "plan_placed", "designed_margin_warnings"]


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
    surface_mesh: vtkPolyData | None = None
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
