"""The planning entry point, :func:`plan_resection`: one resection placed by hand, the
automatic proposal (METHOD.md 8), or several resections evaluated together.

It chooses; :func:`liverplan.planning.plan.plan_placed` plans one placed resection,
:mod:`liverplan.planning.proposal` the automatic ones, :mod:`liverplan.planning.resections`
several at once.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

from ..cases.case import Case
from ..errors import InputError, InvalidPlanError
from .pipeline import PlanParameters, Progress
from .plan import ResectionPlan, _evaluate_resections, plan_placed
from .proposal import plan_from_proposals, propose_resections
from .resections import plan_several

__all__ = ["plan_resection"]


def plan_resection(
    case: Case,
    *,
    method: str = "sphere",
    p_internal=None,
    p_external=None,
    control_points=None,
    view_up: Sequence[float] = (0.0, 0.0, 1.0),
    view_direction: Sequence[float] = (0.0, 1.0, 0.0),
    contour_mode: str = "cut",
    band_thickness_mm: float | None = None,
    contour_points: int = 100,
    power: float = 0.9999,
    grid: tuple[int, int] = (50, 50),
    conform_to_sphere: bool = True,
    surface: str = "bezier",
    degree: tuple[int, int] = (3, 3),
    n_control: tuple[int, int] | None = None,
    mesh_resolution: tuple[int, int] = (200, 200),
    extension_mm: float = 15.0,
    spacing_mm: float | None = None,
    margin_threshold_mm: float = 10.0,
    progress: Progress | None = None,
    tumours: Sequence[int] | None = None,
    name: str = "",
    resections: Sequence[dict] | None = None,
    evaluate: bool = True,
    placement: str = "auto",
) -> ResectionPlan:
    """Plan a parenchyma-sparing resection of a case (METHOD.md 1-6).

    Parameters
    ----------
    case : Case
        Liver, tumour(s), vessels in one world frame (LPS, mm).
    method : "sphere" or "curve"
        "sphere": the contour is where the sphere centred at ``p_external`` through
        ``p_internal`` meets the liver. When neither point is given, ``placement`` decides:
        the automatic proposal (default), or the paper's placement from the camera
        (``view_up``, ``view_direction``; default an anterior view; METHOD.md 1a, then P_I
        is moved deeper along the ray from P_E when that sphere would not hold every
        tumour with ``margin_threshold_mm``: a planning warning says so). Only the sphere
        counts: P_I may lie anywhere on it.
        "curve": ``control_points`` (k, 3) of a closed curve on the liver.
    progress : callable(fraction, message), optional
        Called at the start of every stage.
    tumours : sequence of int, optional
        The (0-based) tumours this resection removes (default: every tumour); the others
        must then be removed by nothing else, and the plan is invalid if they are not.
    name : str
        The resection's name.
    resections : sequence of dict, optional
        Several resections (:mod:`liverplan.planning.resections` specifications: ``method``
        "sphere" / "curve" / "auto", ``p_internal``, ``p_external``, ``control_points``,
        ``tumours``, ``name``, and surface parameters of that resection only); the other
        arguments are their common parameters. All are evaluated at once.
    evaluate : bool
        False: stop after the fit (no volumes, margins; used to plan several resections).
    placement : "auto" or "paper"
        Sphere method without reference points: "auto" (default) plans the best
        automatic proposal (:func:`liverplan.planning.proposal.propose_resections`, METHOD.md 8,
        margin ``margin_threshold_mm``); "paper" places the points by the paper's rule.

    The other parameters are those of :class:`PlanParameters`.

    Returns
    -------
    ResectionPlan, evaluated (volumes, margins and vessel contacts filled in).

    Raises
    ------
    InputError
        Unusable inputs (no tumour, points outside finite range, a sphere that misses the
        liver...).
    InvalidPlanError
        The surface does not separate the liver (ResectionLeakError).
    """
    common = dict(
        view_up=view_up, view_direction=view_direction, contour_mode=contour_mode,
        band_thickness_mm=band_thickness_mm, contour_points=contour_points, power=power, grid=grid,
        conform_to_sphere=conform_to_sphere, surface=surface, degree=degree, n_control=n_control,
        mesh_resolution=mesh_resolution, extension_mm=extension_mm, spacing_mm=spacing_mm,
        margin_threshold_mm=margin_threshold_mm,
    )
    if resections is not None or tumours is not None:
        if resections is None:
            automatic_points = method == "sphere" and p_internal is None and p_external is None
            resections = [dict(
                method="auto" if automatic_points else method, tumours=tumours, name=name,
                **({} if automatic_points else {"p_internal": p_internal, "p_external": p_external,
                                                 "control_points": control_points}),
            )]
        return _plan_several(case, resections, common, progress, evaluate=evaluate)
    if method == "sphere" and (p_internal is None) != (p_external is None):
        raise InputError("give both reference points (p_internal and p_external) or neither")
    if placement not in ("auto", "paper"):
        raise InputError(f"placement must be 'auto' or 'paper', got {placement!r}")
    if method == "sphere" and p_internal is None and placement == "auto":
        checked = PlanParameters(method=method, **common).to_dict()  # bad values refused here, by name
        options = {k: v for k, v in checked.items() if k not in ("method", "view_up", "view_direction")}
        return plan_from_proposals(case, options, progress=progress)
    return plan_placed(
        case, method=method, p_internal=p_internal, p_external=p_external, control_points=control_points,
        progress=progress, name=name, evaluate=evaluate, **common,
    )

def _automatic_resection(case: Case, keywords: dict, *, whole: Case | None = None, tumours=None) -> ResectionPlan:
    """The surface of an "auto" resection: the automatic proposal for its tumours.

    :func:`liverplan.planning.proposal.propose_resections` (METHOD.md 8) for the one group of
    ``tumours`` (0-based in ``whole``), searched on the whole case so the sphere keeps
    clear of the other tumours; without ``whole``, for every tumour of ``case``. The
    proposal's own evaluation (its exact margin) is the only one before the plan's: the
    returned plan is the proposal's, with ``plan.proposal`` set. Raises
    :class:`InvalidPlanError` when no parenchyma-sparing resection keeps ``min`` margin.
    """
    skip = ("p_internal", "p_external", "control_points", "method", "view_up", "view_direction", "margin_threshold_mm",
            "spacing_mm", "progress", "evaluate", "placement")
    options = {k: v for k, v in keywords.items() if k not in skip}
    source = case if whole is None else whole
    group = tuple(range(len(case.tumours))) if whole is None else tuple(int(t) for t in tumours)
    margin = max(float(keywords.get("margin_threshold_mm", 10.0)), 1.0)  # as plan_from_proposals
    (proposal,) = propose_resections(
        source, margin_mm=margin, spacing_mm=keywords.get("spacing_mm"),
        groups=[group], **options,
    )
    if not proposal.valid:
        raise InvalidPlanError(proposal.message)
    return proposal.plan


def _plan_several(case: Case, specs, common: dict, progress: Progress | None, *, evaluate: bool) -> ResectionPlan:
    """Plan every resection of ``specs``, then evaluate them together."""
    start = time.perf_counter()
    resections = plan_several(
        case, specs, plan_one=lambda one, **keywords: plan_resection(one, evaluate=False, **keywords),
        automatic=_automatic_resection, common=common, progress=progress,
    )
    return _evaluate_resections(case, resections, progress, {"planning": time.perf_counter() - start}, evaluate=evaluate)
