"""Automatic parenchyma-sparing proposals: the smallest sphere resection that keeps the margin.

METHOD.md section 8. For each tumour (or a group of tumours resected together) find the
sphere (centre ``P_E``, radius ``R``) that removes the least parenchyma subject to

* ``P_E`` outside the liver (the resected piece is a cap that can be lifted out);
* ``R >= max_t |t - P_E| + margin`` over the group's tumour vertices ``t``;
* no other tumour touched by the sphere;
* the sphere cuts the liver surface in one main loop (checked on the final candidates);

then run the full pipeline (contour, EFA, filling, fit, volumetry, exact margins) on the
best candidates and enlarge ``R`` (or refit with a B-spline) until the *exact* margin of
the fitted surface reaches the target.

The search (:mod:`liverplan.stages.sphere_search`; docs/algorithms.md, "Automatic proposals") parametrises ``P_E`` by a
direction ``u`` from the group's centre ``c`` and a clearance ``h`` beyond the liver
surface along that ray: ``P_E = c + (rho(u) + h) u`` with ``rho(u)`` the exact first exit
of the ray from the liver mesh, so every candidate is outside the liver by construction.
The objective is a cheap surrogate, the liver volume inside the ball counted on a 2 mm
partial-volume grid with a linear ramp at the sphere (smooth in ``P_E`` and ``R``). It is
searched globally (a deterministic Fibonacci set of directions, the best separated ones
refined by Nelder-Mead) before the full pipeline runs on a few final candidates.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import SimpleITK as sitk

from ..cases.case import FIRST_TUMOUR_VALUE, LIVER_VALUE, Case
from ..errors import InputError, InvalidPlanError, LiverPlanError
from ..stages.sphere_search import LiverField, group_search
from ..stages.sphere_search import trade_off as trade_off_table
from .pipeline import PlanParameters, _fit_surface
from .plan import MARGIN_LOSS_PHRASE, _evaluate_resections, plan_placed
from .resections import Resection

__all__ = ["Proposal", "propose_resections", "plan_from_proposals", "from_proposal", "TRADE_OFF_MARGINS_MM"]

log = logging.getLogger(__name__)

#: Margins of the trade-off table (mm); the target margin is added.
TRADE_OFF_MARGINS_MM = (1.0, 5.0, 10.0)
#: The B-spline refit is tried when the caller's surface loses more margin than this (mm).
SPLINE_SWITCH_MM = 0.25
_FINAL_CANDIDATES = 2


@dataclass(frozen=True, eq=False)
class Proposal:
    """One proposed sphere resection of a tumour or a group of tumours.

    Attributes
    ----------
    tumours : tuple of int
        0-based indices (into ``case.tumours``) of the tumours this resection removes.
    p_external : (3,) float ndarray
        Centre of the sphere (outside the liver), LPS mm.
    radius_mm : float
        Radius of the sphere.
    target_margin_mm : float
        The margin asked for.
    predicted_resected_ml : float
        Surrogate liver volume inside the ball (2 mm partial-volume grid).
    resected_ml, remnant_percent : float or None
        Exact volumetry of the proposal's plan (None when no plan could be made).
    margin_mm : float or None
        Exact margin of the fitted surface: the smallest over the group's tumours.
    valid : bool
        True when the plan is valid and keeps at least ``min_margin_mm``.
    plan : ResectionPlan or None
        The evaluated plan of this sphere (None when none is valid).
    trade_off : tuple of dict
        ``{"margin_mm", "predicted_resected_ml", "radius_mm"}`` of the best sphere at each
        margin of :data:`TRADE_OFF_MARGINS_MM` and the target (surrogate volumes): what each
        millimetre of margin costs.
    vessel_crossings : tuple of dict
        ``{"vessel", "calibre_mm", "area_mm2"}`` of every portal / hepatic crossing of the
        plan's surface.
    message : str
        Empty, or why no (or a weaker) parenchyma-sparing resection is proposed.
    warnings : tuple of str
    """

    tumours: tuple
    p_external: np.ndarray
    radius_mm: float
    target_margin_mm: float
    predicted_resected_ml: float
    resected_ml: float | None = None
    remnant_percent: float | None = None
    margin_mm: float | None = None
    valid: bool = False
    plan: Any = None
    trade_off: tuple = ()
    vessel_crossings: tuple = ()
    message: str = ""
    warnings: tuple = field(default_factory=tuple)

    @property
    def p_internal(self) -> np.ndarray:
        """A point of the sphere (towards the tumours): the plan's P_I."""
        if self.plan is not None and self.plan.p_internal is not None:
            return np.asarray(self.plan.p_internal)
        return self.p_external + self.radius_mm * np.array([0.0, 0.0, -1.0])

    def summary(self) -> dict[str, Any]:
        """Plain JSON types (for ``--json`` and the report)."""
        return {
            "tumours": [int(t) + 1 for t in self.tumours],
            "p_external": [float(v) for v in self.p_external],
            "radius_mm": float(self.radius_mm),
            "target_margin_mm": float(self.target_margin_mm),
            "predicted_resected_ml": float(self.predicted_resected_ml),
            "resected_ml": None if self.resected_ml is None else float(self.resected_ml),
            "remnant_percent": None if self.remnant_percent is None else float(self.remnant_percent),
            "margin_mm": None if self.margin_mm is None else float(self.margin_mm),
            "valid": bool(self.valid),
            "trade_off": [dict(row) for row in self.trade_off],
            "vessel_crossings": [dict(row) for row in self.vessel_crossings],
            "message": self.message,
            "warnings": list(self.warnings),
        }


def _sub_case(case: Case, group: tuple, label: sitk.Image | None = None) -> Case:
    """The case with only the group's tumours (the others become parenchyma in its labels).

    ``label``: the case's labelmap already made (merged tumour labels, meshes voxelised),
    reused so the plans do not voxelise the meshes again."""
    keep = [case.tumours[i] for i in group]
    source = case.liver_label if label is None else label
    label = source
    # Every tumour kept, in order: the labels are the case's (no copy of the whole image).
    if label is not None and tuple(group) != tuple(range(len(case.tumours))):
        array = sitk.GetArrayFromImage(label)
        values = [FIRST_TUMOUR_VALUE + i for i in group]
        other = (array >= FIRST_TUMOUR_VALUE) & ~np.isin(array, values)
        array[other] = LIVER_VALUE
        label = sitk.GetImageFromArray(array)
        label.CopyInformation(source)
    return replace(case, tumours=keep, liver_label=label, tumour_label=None if label is not None else case.tumour_label)


def _p_internal(sub: Case, p_external, radius) -> np.ndarray:
    from ..kernels.geometry import centre_of_mass

    towards = np.mean([centre_of_mass(t) for t in sub.tumours], axis=0) - p_external
    return p_external + radius * towards / np.linalg.norm(towards)


def _screen(sub: Case, p_external, radius, options, others_meshes) -> tuple[float, float]:
    """Margin of the fitted surface without volumetry (contour -> EFA -> fill -> fit -> mesh,
    distances of all its vertices to the tumours): a lower bound of the plan's in-liver
    margin, in a fraction of the full pipeline's time. Also the skirt length that takes the
    skirt's outer ring out of the liver everywhere (the plan's rule, doubled up to three
    times when a ring vertex is still inside: such a surface would leak). Returns
    ``(margin_mm, extension_mm)``. Raises when the sphere cuts the liver in more than one
    main loop, the skirt cannot leave the liver, or the surface touches another tumour."""
    from ..kernels import efa as fourier
    from ..kernels.distance import signed_distances
    from ..kernels.geometry import points_of
    from ..stages import contour as contours
    from ..stages.extension import extend_grid_mesh
    from ..stages.filling import Sphere, fill_contour
    from ..stages.margins import safety_margins

    keys = ("contour_mode", "band_thickness_mm", "contour_points", "power", "grid", "surface", "degree", "n_control",
            "mesh_resolution", "extension_mm")
    parameters = PlanParameters(**{k: options[k] for k in keys if options.get(k) is not None})
    loop = contours.spherical_contour(
        sub.liver, _p_internal(sub, p_external, radius), p_external, mode=parameters.contour_mode,
        thickness_mm=parameters.band_thickness_mm,
    )
    others_length = sum(float(np.linalg.norm(np.diff(o, axis=0), axis=1).sum()) for o in loop.other_loops)
    if others_length > 0.05 * loop.length_mm:
        raise InvalidPlanError("the sphere cuts the liver surface in more than one loop")
    smooth = fourier.fit(loop.points, power=parameters.power).resample(parameters.contour_points)
    sphere = Sphere(tuple(p_external), radius)
    fitted = _fit_surface(fill_contour(smooth, shape=parameters.grid, conform=sphere), parameters)
    resolution = parameters.mesh_resolution
    mesh = fitted.mesh(resolution=resolution)
    if others_meshes and any(m.cuts_tumour for m in safety_margins(mesh, others_meshes)):
        raise InvalidPlanError("the fitted surface passes through another tumour")
    margin = float(min(m.min_mm for m in safety_margins(mesh, sub.tumours)))
    if parameters.extension_mm == 0:
        return margin, 0.0  # no skirt asked for
    extension = max(parameters.extension_mm, 2.0 * float(fitted.fit_max_mm))
    ring = 2 * (resolution[0] - 1) + 2 * (resolution[1] - 1)
    for _ in range(4):
        skirt = extend_grid_mesh(mesh, resolution, extension, sphere=sphere, contour=smooth)
        if float(signed_distances(points_of(skirt)[-ring:], sub.liver).min()) > 0:
            return margin, round(extension, 3)
        extension *= 2.0
    raise InvalidPlanError("the surface's skirt does not leave the liver: the sphere's cut is not one cap")


class _Progress:
    """Forwards progress monotonically: the search takes the first fifth, each full
    evaluation the rest (a second evaluation does not move the bar back)."""

    def __init__(self, progress) -> None:
        self.progress = progress
        self.last = 0.0

    def __call__(self, fraction: float, message: str) -> None:
        if self.progress is None:
            return
        self.last = max(self.last, min(0.99, 0.2 + 0.8 * float(fraction)))
        self.progress(self.last, message)


def _evaluate(sub: Case, case: Case, p_external, radius, margin, options, others) -> tuple[Any, float]:
    """The full plan of a sphere and its exact margin (min over the group), or raise."""
    from ..stages.margins import in_liver_part, safety_margins

    options = dict(options)
    progress = options.pop("progress", None)
    plan = plan_placed(sub, p_internal=_p_internal(sub, p_external, radius), p_external=p_external,
                       margin_threshold_mm=margin, progress=progress, **options)
    if any(m.cuts_tumour for m in plan.margins):
        raise InvalidPlanError("the fitted surface passes through the tumour")
    if others:
        inside = in_liver_part(plan.surface_mesh, case.liver)
        if any(m.cuts_tumour for m in safety_margins(inside, [case.tumours[i] for i in others])):
            raise InvalidPlanError("the fitted surface passes through another tumour")
    return plan, float(min(m.min_mm for m in plan.margins))


def _finalise(case, group, candidates, margin, min_margin, options, others, avoid_vessels_mm, label=None):
    """The margin holds after fitting (METHOD.md 8): for each candidate sphere, the fitted
    surface's margin is screened and R enlarged by the shortfall (a B-spline refit is tried
    first when the Bezier patch loses margin); then the full pipeline gives the exact
    margin, and R grows again if that is still short. Returns the best
    ``(margin_mm, resected_ml, plan, P_E, R)`` (the first reaching the target, else the
    largest margin) and notes on the rejected candidates."""
    sub = _sub_case(case, group, label)
    others_meshes = [case.tumours[i] for i in others]
    best = None
    notes: list[str] = []
    kept: list[np.ndarray] = []
    for _, p_external, radius in candidates:
        if any(np.linalg.norm(p_external - other) < 3.0 for other in kept):
            continue  # the same optimum reached from another start
        kept.append(p_external)
        variants = [dict(options)]
        if options.get("surface") in (None, "bezier"):
            # A B-spline follows the spherical cut more closely than one Bezier patch.
            variants.append(dict(options, surface="bspline", n_control=(12, 12)))
        screened: list = []

        def screen(opts, p_external=p_external, radius=radius, screened=screened):
            screened.extend(_screened(sub, p_external, radius, opts, others_meshes, notes))

        screen(variants.pop(0))
        # The other surface only when the caller's loses margin (or fails): it costs a screen.
        if variants and (not screened or screened[0][0] < margin - SPLINE_SWITCH_MM):
            screen(variants.pop(0))
        # The caller's surface first when it keeps the margin, else the one that loses least.
        screened.sort(key=lambda item: (item[0] < margin - SPLINE_SWITCH_MM, -item[0]))
        while screened:
            value, opts = screened.pop(0)
            record = _grow_until_margin(sub, case, p_external, radius, value, margin, opts, others, others_meshes, notes)
            if record is None:
                if variants and not screened:
                    screen(variants.pop(0))
                continue
            plan = record[2]
            crossings = [c for c in plan.vessel_contacts if avoid_vessels_mm is not None and c.calibre_mm > avoid_vessels_mm]
            if crossings:
                notes.append(f"it divides a vessel of {max(c.calibre_mm for c in crossings):.1f} mm calibre")
                continue
            if best is None or (best[0] < margin and record[0] > best[0]):
                best = record
            break
        if best is not None and best[0] >= margin:
            break
    return best, notes


def _screened(sub, p_external, radius, opts, others_meshes, notes) -> list:
    """``[(screened margin, options with the skirt length)]``, or [] with a note."""
    try:
        value, extension = _screen(sub, p_external, radius, opts, others_meshes)
    except LiverPlanError as error:
        log.debug("candidate P_E %s, R %.2f mm rejected: %s", np.round(p_external, 2), radius, error)
        notes.append(str(error).split(":")[0])
        return []
    return [(value, dict(opts, extension_mm=extension))]


def _grow_until_margin(sub, case, p_external, radius, screened, margin, opts, others, others_meshes, notes):
    """Enlarge R by the screened, then the exact, shortfall; the full plan or None."""
    try:
        log.debug("R %.2f mm, %s surface: screened margin %.2f mm", radius, opts.get("surface"), screened)
        if screened < margin:
            # The fitted surface follows the sphere: its margin grows with R one for one
            # (the exact margin below is the check).
            radius += (margin - screened) + 0.05
        for _ in range(3):
            plan, exact = _evaluate(sub, case, p_external, radius, margin, opts, others)
            log.debug("R %.2f mm, %s surface: exact margin %.2f mm", radius, opts.get("surface"), exact)
            if exact >= margin:
                break
            radius += (margin - exact) + 0.05
    except LiverPlanError as error:
        log.debug("candidate P_E %s, R %.2f mm rejected: %s", np.round(p_external, 2), radius, error)
        notes.append(str(error).split(":")[0])
        return None
    return exact, plan.volumes["resected_ml"], plan, p_external, radius


def _propose_group(case, field_, group, margin, min_margin, options, avoid_vessels_mm, seed, evaluate):
    search, found = group_search(case, field_, group, margin, seed)
    centre = search.centre
    others = [i for i in range(len(case.tumours)) if i not in group]
    trade = trade_off_table(search, TRADE_OFF_MARGINS_MM + (margin,), seed, found[0][1] - centre, {margin: found}) if found else ()
    if not found:
        return Proposal(
            tumours=tuple(group), p_external=np.full(3, np.nan), radius_mm=float("nan"), target_margin_mm=margin,
            predicted_resected_ml=float("inf"), trade_off=trade,
            message=f"no sphere removes tumour(s) {', '.join(str(i + 1) for i in group)} with {margin:g} mm "
            "without touching another tumour",
        )
    _, p_external, radius = found[0]
    predicted = search.blocks.ball_ml(p_external, radius)
    if not evaluate:
        return Proposal(tuple(group), p_external, radius, margin, predicted, trade_off=trade)
    # The labelmap made for the search serves the plans too (not when a spacing is asked
    # for: the plans then voxelise the meshes at that spacing, as plan_resection does).
    label = field_.label if options.get("spacing_mm") is None else None
    best, notes = _finalise(
        case, group, found[:_FINAL_CANDIDATES], margin, min_margin, options, others, avoid_vessels_mm, label
    )
    names = ", ".join(str(i + 1) for i in group)
    if best is None or best[0] < min_margin:
        achieved = "" if best is None else f"; best {best[0]:.1f} mm"
        why = f" ({'; '.join(sorted(set(notes)))})" if notes and best is None else ""
        return Proposal(
            tuple(group), p_external, radius, margin, predicted, trade_off=trade,
            margin_mm=None if best is None else best[0],
            message=f"no parenchyma-sparing resection of tumour {names} keeps {margin:g} mm{achieved}{why}: "
            f"below the {min_margin:g} mm minimum there is no parenchyma-sparing resection for it",
        )
    exact, resected, plan, p_external, radius = best
    warnings = []
    message = ""
    if exact < margin:
        message = (
            f"no parenchyma-sparing resection of tumour {names} keeps {margin:g} mm; best {exact:.1f} mm "
            f"(at least the {min_margin:g} mm minimum)"
        )
        warnings.append(message)
    crossings = tuple(
        {"vessel": c.vessel, "calibre_mm": round(float(c.calibre_mm), 2), "area_mm2": round(float(c.area_mm2), 2)}
        for c in plan.vessel_contacts
    )
    proposal = Proposal(
        tumours=tuple(group), p_external=np.asarray(p_external, dtype=np.float64), radius_mm=float(radius),
        target_margin_mm=margin, predicted_resected_ml=search.blocks.ball_ml(p_external, radius),
        resected_ml=float(resected), remnant_percent=float(plan.volumes["remnant_percent"]), margin_mm=exact,
        valid=True, trade_off=trade, vessel_crossings=crossings, message=message,
        warnings=tuple(warnings) + tuple(plan.warnings),
    )
    plan = replace(plan, planning_warnings=tuple(plan.planning_warnings) + tuple(warnings))
    return replace(proposal, plan=replace(plan, proposal=proposal))


def _groups(case, field_, margin, seed) -> list[tuple]:
    """Tumour groups: start from singletons, merge the closest pair while one joint sphere
    is smaller than the two separate ones (or a separate one is impossible)."""
    from ..kernels.geometry import points_of

    count = len(case.tumours)
    groups = [(i,) for i in range(count)]
    if count == 1:
        return groups
    points = [points_of(t) for t in case.tumours]

    def cost(group):
        search, found = group_search(case, field_, group, margin, seed)
        return search.blocks.ball_ml(found[0][1], found[0][2]) if found else np.inf

    costs = {g: cost(g) for g in groups}
    while len(groups) > 1:
        from scipy.spatial import cKDTree

        pairs = []
        for a in range(len(groups)):
            for b in range(a + 1, len(groups)):
                gap = cKDTree(np.vstack([points[i] for i in groups[a]])).query(np.vstack([points[i] for i in groups[b]]))[0].min()
                # Groups far apart never gain from one sphere (it would hold the parenchyma between).
                if gap <= 2.0 * margin + 20.0:
                    pairs.append((gap, a, b))
        merged = False
        for _, a, b in sorted(pairs):
            joint = tuple(sorted(groups[a] + groups[b]))
            costs[joint] = costs.get(joint) or cost(joint)
            if costs[joint] < costs[groups[a]] + costs[groups[b]]:
                groups = [g for k, g in enumerate(groups) if k not in (a, b)] + [joint]
                merged = True
                break
        if not merged:
            break
    return sorted(groups)


def propose_resections(
    case: Case,
    *,
    margin_mm: float = 10.0,
    min_margin_mm: float = 1.0,
    avoid_vessels_mm: float | None = None,
    groups=None,
    evaluate: bool = True,
    seed: int = 0,
    spacing_mm: float | None = None,
    **plan_options,
) -> list[Proposal]:
    """Proposed parenchyma-sparing sphere resections, one per tumour or tumour group.

    Parameters
    ----------
    case : Case
        Liver, tumours and vessels (LPS mm).
    margin_mm : float
        Target safety margin.
    min_margin_mm : float
        Below this exact margin no resection is proposed for a tumour (its proposal has
        ``valid=False`` and a ``message``). Between it and the target the best achievable
        margin is proposed with a warning.
    avoid_vessels_mm : float, optional
        Exclude candidates whose surface divides a vessel of a larger calibre (mm).
    groups : sequence of sequences of int, optional
        Tumour groups (0-based) to propose for; default: found automatically (tumours are
        grouped while one joint resection is smaller than separate ones).
    evaluate : bool
        Run the full pipeline on the final candidates (default). False returns the
        surrogate optimum only (``resected_ml``, ``margin_mm`` and ``plan`` None).
    seed : int
        Seed of the direction lattice's rotation (the search is deterministic).
    spacing_mm : float, optional
        Voxel size of the labelmap (as in :func:`liverplan.plan_resection`).
    **plan_options
        Keyword options of :func:`liverplan.plan_resection` for the evaluated plans
        (``surface``, ``power``, ``mesh_resolution``...).

    Returns
    -------
    list of Proposal, in the order of their first tumour.
    """
    if not case.tumours:
        raise InputError(f"case {case.name!r} has no tumour: there is nothing to propose a resection for")
    if not (np.isfinite(margin_mm) and margin_mm > 0 and np.isfinite(min_margin_mm) and 0 <= min_margin_mm <= margin_mm):
        raise InputError(
            f"margins must satisfy 0 <= min_margin_mm <= margin_mm, got {min_margin_mm!r} and {margin_mm!r}"
        )
    label = case.labelmap(spacing_mm)
    field_ = LiverField(case, label)
    options = dict(plan_options, spacing_mm=spacing_mm)
    if groups is None:
        groups = _groups(case, field_, float(margin_mm), seed)
    else:
        groups = [tuple(sorted(int(i) for i in g)) for g in groups]
        if any(i < 0 or i >= len(case.tumours) for g in groups for i in g):
            raise InputError(f"groups name tumours outside 0..{len(case.tumours) - 1}")
    return [
        _propose_group(case, field_, g, float(margin_mm), float(min_margin_mm), options, avoid_vessels_mm, seed, evaluate)
        for g in groups
    ]


def from_proposal(proposal, name: str = "") -> Resection:
    """The "auto" resection of an evaluated, valid :class:`~liverplan.planning.proposal.Proposal`:
    its plan's surface, for the proposal's tumours (0-based in the whole case)."""
    one = proposal.plan
    # Its margin-loss warnings named the tumours of the proposal's own case: the plan of
    # several resections checks them again, numbered in the whole case.
    warnings = tuple(w for w in one.planning_warnings if MARGIN_LOSS_PHRASE not in w)
    return Resection(
        method="auto", parameters=one.parameters, contour_points=one.contour_points, efa=one.efa, surface=one.surface,
        tumours=tuple(proposal.tumours), name=name, p_internal=one.p_internal, p_external=one.p_external,
        planning_warnings=warnings, proposal=proposal,
    )


def plan_from_proposals(case: Case, options: dict, *, progress=None):
    """The automatic plan of :func:`liverplan.plan_resection` (METHOD.md 8).

    One proposal: its plan, with the proposal in ``plan.proposal``. Several (separated
    tumours): one plan with one "auto" resection per proposal, evaluated together (every
    surface a barrier in one labelling), each resection keeping its proposal. When a
    tumour has no separate parenchyma-sparing resection, the joint sphere of every tumour
    is planned instead if it is valid (a planning warning says why), else
    :class:`InvalidPlanError` names the tumours.
    """
    import time

    start = time.perf_counter()
    # A sphere designed for no margin would touch the tumour: below 1 mm (e.g. a 0 mm
    # threshold, "flag nothing") the proposal keeps at least the 1 mm minimum.
    margin = max(float(options.get("margin_threshold_mm", 10.0)), 1.0)
    plan_options = {k: v for k, v in options.items() if k not in ("margin_threshold_mm", "spacing_mm")}
    forward = _Progress(progress)
    if progress is not None:
        progress(0.0, "proposal search")
        plan_options["progress"] = forward
    spacing = options.get("spacing_mm")
    proposals = propose_resections(case, margin_mm=margin, spacing_mm=spacing, **plan_options)
    invalid = [p for p in proposals if not p.valid]
    if len(proposals) > 1 and not invalid:
        resections = [from_proposal(p, f"resection {n + 1}") for n, p in enumerate(proposals)]
        plan = _evaluate_resections(
            case, resections, None if progress is None else forward, {"proposal": time.perf_counter() - start},
        )
        if progress is not None:
            progress(1.0, "done")
        return plan
    note = None
    if len(proposals) > 1:
        proposal = propose_resections(
            case, margin_mm=margin, spacing_mm=spacing, groups=[tuple(range(len(case.tumours)))], **plan_options
        )[0]
        if not proposal.valid:
            raise InvalidPlanError("; ".join(p.message for p in invalid))
        note = (
            f"one sphere removes all {len(case.tumours)} tumours ({proposal.resected_ml:.1f} ml) because "
            + "; ".join(p.message for p in invalid)
        )
    else:
        proposal = proposals[0]
    if not proposal.valid:
        raise InvalidPlanError(proposal.message)
    plan = proposal.plan
    timings = dict(plan.timings, **{"proposal": time.perf_counter() - start})
    if progress is not None:
        progress(1.0, "done")
    return replace(plan, timings=timings, planning_warnings=tuple(plan.planning_warnings) + ((note,) if note else ()))
