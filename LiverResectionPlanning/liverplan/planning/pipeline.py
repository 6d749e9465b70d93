"""The stages of one resection, from its parameters to its evaluated results.

:class:`PlanParameters` (every parameter of a resection), the :data:`Progress` callback, the
stage timer, and the stages :func:`liverplan.planning.plan.plan_placed` and
:meth:`liverplan.planning.plan.ResectionPlan.reevaluate` run (METHOD.md 1-6): tumour point,
margin-keeping sphere, surface fit, surface mesh with its skirt, and the evaluation (mesh,
volumetry, margins, vessel contacts). This module builds no plan:
:mod:`liverplan.planning.plan` imports it, never the other way round.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from vtkmodules.vtkCommonDataModel import vtkPolyData

from ..cases.case import Case
from ..errors import InputError
from . import planreader

__all__ = ["PlanParameters", "Progress", "SURFACE_TYPES", "METHODS"]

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


#: Run volumetry in a worker thread beside the distance stages (False: one after the other,
#: the same numbers; the tests compare both).
PARALLEL_STAGES = True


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

    def start(self, stages) -> Callable[[], tuple]:
        """Run ``stages`` one after the other in a worker thread while the caller goes on.

        ``stages`` is a list of ``(name, weight, function, args, kwargs)``. The first is
        reported now; the caller reports the others with :meth:`announce` where they
        would have run (progress stays on the calling thread, which Slicer's callback
        needs, and in the order of a serial run). Returns ``finish()``, which joins the
        thread and returns ``(results, failure)``: the results of the stages that ran, and
        ``(stage name, exception)`` of the one that failed (the worker stops there) or
        None. Call it on every path: no thread outlives the evaluation.
        """
        import threading

        name, weight = stages[0][:2]
        if self.progress is not None:
            self.progress(self.fraction, name)
        self.timings[name] = 0.0  # keeps the stages' order in the timings
        self.fraction = min(1.0, self.fraction + weight)
        outcome: dict[str, Any] = {"results": [], "seconds": {}}

        def work() -> None:
            try:
                for stage, _, function, args, kwargs in stages:
                    begin = time.perf_counter()
                    outcome["results"].append(function(*args, **kwargs))
                    outcome["seconds"][stage] = time.perf_counter() - begin
            except BaseException as error:  # handed to the caller by finish()
                outcome["error"], outcome["failed"] = error, stage

        thread = threading.Thread(target=work, name=f"liverplan {name}", daemon=True)
        if PARALLEL_STAGES:
            thread.start()
        else:
            work()

        def finish() -> tuple[list, tuple[str, BaseException] | None]:
            if thread.ident is not None:  # started (not run here serially)
                thread.join()
            self.timings.update(outcome["seconds"])
            for stage, seconds in outcome["seconds"].items():
                log.debug("%s: %.1f ms (in a worker thread)", stage, seconds * 1000)
            failure = (outcome["failed"], outcome["error"]) if "error" in outcome else None
            return outcome["results"], failure

        return finish

    def run_announced(self, name: str, function: Callable, *args, **kwargs):
        """Run and time a stage already reported with :meth:`announce`."""
        start = time.perf_counter()
        result = function(*args, **kwargs)
        self.timings[name] = time.perf_counter() - start
        log.debug("%s: %.1f ms", name, self.timings[name] * 1000)
        return result

    def announce(self, name: str, weight: float) -> None:
        """Report a stage that :meth:`start` runs in its worker, where it would have run."""
        if self.progress is not None:
            self.progress(self.fraction, name)
        self.timings.setdefault(name, 0.0)
        self.fraction = min(1.0, self.fraction + weight)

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


def _surface_mesh(surface, parameters: PlanParameters, sphere, pole, contour) -> vtkPolyData:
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
    from ..kernels.bspline import single_threaded_blas
    from ..kernels.distance import evaluating

    mesh = timer.run("mesh", 0.05, _surface_mesh, surface, parameters, sphere, pole, contour)
    # Two threads already keep both cores busy: BLAS threads (the margins' area sums) only
    # wait for a core and spin (a third of the margins' CPU time on liver-case-a).
    with single_threaded_blas(), evaluating():
        return _evaluate_mesh(mesh, case, parameters, timer)


def _evaluate_mesh(mesh, case: Case, parameters: PlanParameters, timer: _StageTimer) -> dict[str, Any]:
    from ..stages import labelmaps
    from ..stages import margins as margin_stage
    from ..stages import volumetry as volumetry_stage

    label = timer.run("labelmap", 0.1, labelmaps.case_labelmap, case, parameters.spacing_mm)
    # Volumetry and the margin map need only the mesh, the labelmap and the tumours: they run
    # in a worker thread while the clip and the vessel contacts (the liver and the vessels)
    # run here; the margins (the tumours again) follow once the worker is done. So no VTK
    # object but the resection mesh, which every stage only reads, is used by both threads
    # at once, even with a VTK whose calls release the GIL (this one's hold it). SimpleITK,
    # scipy and numpy release it: the two threads then share the cores.
    threshold = parameters.margin_threshold_mm
    map_options = {
        "threshold_mm": threshold, "exact_below_mm": threshold,
        "exact_within_mm": threshold + margin_stage.MAP_EXACT_BEYOND_THRESHOLD_MM,
    }
    worker_done = timer.start([
        ("volumetry", 0.2, volumetry_stage.resection_volumes, (label, mesh), {"tumours": case.tumours}),
        ("margin map", 0.02, margin_stage.margin_map, (mesh, case.tumours), map_options),
    ])
    errors: dict[str, BaseException] = {}
    try:
        # Margins and vessel contacts both measure the part of the surface inside the liver.
        inside = timer.run("clip to liver", 0.03, margin_stage.in_liver_part, mesh, case.liver)
    except BaseException as error:
        errors["clip to liver"] = error
    # Progress in the serial order: margins and the map come before the contacts.
    timer.announce("margins", 0.07)
    timer.announce("margin map", 0.02)
    if not errors:
        try:
            contacts = timer.run("vessel contacts", 0.03, margin_stage.vessel_contacts, inside, case.vessels)
        except BaseException as error:
            errors["vessel contacts"] = error
    results, failure = worker_done()
    if failure is not None:
        errors[failure[0]] = failure[1]
    if "volumetry" not in errors and "clip to liver" not in errors:
        try:
            margins = timer.run_announced(
                "margins", margin_stage.safety_margins, inside, case.tumours, threshold_mm=threshold
            )
        except BaseException as error:
            errors["margins"] = error
    # The error a serial run would have raised: that of the first stage that failed.
    for stage in ("volumetry", "clip to liver", "margins", "margin map", "vessel contacts"):
        if stage in errors:
            raise errors[stage]
    volumetry, mesh = results
    timer.done()
    return {
        "surface_mesh": mesh,
        "volumes": volumetry.volumes(),
        "volumetry": volumetry,
        "margins": tuple(margins),
        "vessel_contacts": tuple(contacts),
        "evaluation_warnings": tuple(volumetry.warnings) + case.input_warnings(label),
    }
