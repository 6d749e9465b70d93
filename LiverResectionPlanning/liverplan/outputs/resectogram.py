"""Resectograms: the resection surface unrolled into its (u, v) parameter square.

After Meng et al., "Resectograms: planning liver resections with a 2D map of the cut"
(VCBM 2023, the main view of Slicer-Liver): every sample ``S(u, v)`` of a resection surface
(:meth:`~liverplan.stages.surface.BezierSurface.evaluate`, its own evaluator) carries its exact
signed distance (:mod:`liverplan.kernels.distance`, negative inside) to the nearest tumour, to each
vessel ("portal", "hepatic") and to the liver surface. The map shows at a glance where
along the cut the margin is thin and which vessels the cut divides:

- the in-liver region (liver distance <= 0: where the surface actually cuts parenchyma),
  outlined; outside it the map is pale;
- the vessel crossings of :func:`liverplan.stages.margins.vessel_contacts` (those of the plan when
  it has them), each at the (u, v) of its cross-section's centre, with its calibre;
- the point of smallest margin (the in-liver sample nearest a tumour, refined).

Colours are those of the margin map (:func:`liverplan.outputs.render.margin_colours`: steps at 0,
the threshold and threshold + uncertainty), for the tumour and the vessel panels alike.

This module computes the maps; :mod:`liverplan.outputs.resectogram_drawing` draws them
(:meth:`Resectogram.image`, :meth:`Resectogram.png`) and reads them between samples
(:func:`~liverplan.outputs.resectogram_drawing.sample`).

``lp.resectogram(plan, case)`` calls :func:`resectogram` (this module is callable)::

    maps = lp.resectogram(plan, case)          # one Resectogram per resection
    maps[0].tumour_mm                          # (n_u, n_v) mm over maps[0].u, maps[0].v
    png = maps[0].png()                        # the figure of the report
"""

from __future__ import annotations

import sys
import types
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree
from vtkmodules.util import numpy_support
from vtkmodules.vtkCommonDataModel import vtkImageData, vtkPolyData
from vtkmodules.vtkFiltersCore import vtkContourFilter, vtkStripper

from ..errors import InputError
from ..kernels.distance import closed_surface, exact_signed, longest_edge_of, signed_near
from ..kernels.geometry import points_of
from ..kernels.grids import grid_triangles
from .resectogram_drawing import _figure_png, _map_image

__all__ = ["Crossing", "Resectogram", "resectogram", "surface_resectogram", "resections", "DEFAULT_RESOLUTION"]

#: Samples (n_u, n_v) of the (u, v) square: about 1 mm apart on a 130 mm cut.
DEFAULT_RESOLUTION = (128, 128)

# A crossing's centre farther than this from the patch lies on the extension skirt.
_SKIRT_OFFSET_MM = 1.0


@dataclass(frozen=True)
class Crossing:
    """A vessel crossing placed on the resectogram.

    Attributes
    ----------
    vessel : str
    index : int
        Number within that vessel (largest cross-section first, as in ``vessel_contacts``).
    calibre_mm, area_mm2 : float
        Of the :class:`~liverplan.stages.margins.VesselContact`.
    centre_mm : (3,) float ndarray
        Centre of the cross-section, LPS mm.
    uv : (2,) float ndarray
        Parameters of the patch point nearest the centre.
    offset_mm : float
        Distance from the centre to ``S(uv)``.
    on_skirt : bool
        The crossing lies on the extension skirt beyond the patch's edge (``uv`` is then on
        the square's border, the nearest patch point).
    """

    vessel: str
    index: int
    calibre_mm: float
    area_mm2: float
    centre_mm: np.ndarray
    uv: np.ndarray
    offset_mm: float
    on_skirt: bool


@dataclass(frozen=True, eq=False)
class Resectogram:
    """Distances over the (u, v) square of one resection surface.

    Arrays are indexed ``[i, j]`` at ``(u[i], v[j])`` and read-only.

    Attributes
    ----------
    name : str
        The resection ("resection 1", ...).
    u, v : (n_u,), (n_v,) float ndarrays
        Parameters of the samples, uniform in [0, 1].
    points_mm : (n_u, n_v, 3) float ndarray
        ``S(u, v)``, LPS mm.
    tumour_mm : (n_u, n_v) float ndarray
        Exact signed distance to the nearest tumour (negative inside one), mm.
    tumour_index : (n_u, n_v) int ndarray
        Which tumour is nearest (0-based, the case's order).
    vessel_mm : dict of str -> (n_u, n_v) float ndarray
        Exact signed distance to each vessel of the case, mm.
    liver_mm : (n_u, n_v) float ndarray
        Exact signed distance to the liver surface (negative inside), mm.
    in_liver : (n_u, n_v) bool ndarray
        ``liver_mm <= 0``: the surface cuts parenchyma there.
    outline_uv : tuple of (k, 2) float ndarrays
        The in-liver region's boundary (``liver_mm = 0``, linear interpolation) as polylines
        in (u, v); a closed one repeats its first point. Where the region reaches the
        square's border the cut goes on along the skirt.
    crossings : tuple of Crossing
    min_margin_mm : float
        Smallest ``tumour_mm`` over the in-liver region (refined between samples).
    min_uv : (2,) float ndarray
    min_on_surface_mm, min_on_tumour_mm : (3,) float ndarrays
        The closest surface-tumour point pair, LPS mm.
    min_tumour_index : int
    threshold_mm, uncertainty_mm : float
        The colour steps (margin threshold and the uncertainty band above it).
    """

    name: str
    u: np.ndarray
    v: np.ndarray
    points_mm: np.ndarray
    tumour_mm: np.ndarray
    tumour_index: np.ndarray
    vessel_mm: dict
    liver_mm: np.ndarray
    in_liver: np.ndarray
    outline_uv: tuple
    crossings: tuple
    min_margin_mm: float
    min_uv: np.ndarray
    min_on_surface_mm: np.ndarray
    min_on_tumour_mm: np.ndarray
    min_tumour_index: int
    threshold_mm: float
    uncertainty_mm: float

    @property
    def portal_mm(self) -> np.ndarray | None:
        """Signed distance to the "portal" vessel (None when the case has none)."""
        return self.vessel_mm.get("portal")

    @property
    def hepatic_mm(self) -> np.ndarray | None:
        """Signed distance to the "hepatic" vessel (None when the case has none)."""
        return self.vessel_mm.get("hepatic")

    def image(self, quantity: str = "tumour", *, size: int = 256) -> np.ndarray:
        """The map of one quantity as an RGB image, ``(size, size, 3)`` uint8.

        ``quantity`` is "tumour" or a vessel name. Column x is ``u = x / (size - 1)``, row
        y is ``v = 1 - y / (size - 1)`` (v up). Margin-map colours, pale outside the liver,
        the in-liver outline black, the crossings of that vessel (or, for "tumour", the
        smallest-margin point) marked.
        """
        if quantity != "tumour" and quantity not in self.vessel_mm:
            raise InputError(f"unknown quantity {quantity!r}: choose 'tumour' or one of {sorted(self.vessel_mm)}")
        return _map_image(self, quantity, int(size))

    def png(self, *, panel_px: int = 240) -> bytes:
        """The report's figure: one panel per quantity, marks, labels and the colour steps."""
        return _figure_png(self, int(panel_px))


def resections(plan) -> Iterator[tuple[str, object, vtkPolyData | None]]:
    """(name, surface, mesh) of each resection of a plan, in order.

    ``mesh`` is the evaluated mesh with its skirt, or None for a plan not evaluated (or
    read from a file). A plan with a ``resections`` sequence (items with ``surface``,
    optionally ``name`` and ``surface_mesh``) yields each; otherwise the plan's own.
    """
    several = getattr(plan, "resections", None)
    if several:
        for number, item in enumerate(several):
            name = getattr(item, "name", None) or f"resection {number + 1}"
            yield str(name), item.surface, getattr(item, "surface_mesh", None)
        return
    yield "resection 1", plan.surface, plan.surface_mesh


def resectogram(
    plan, case, *, resolution=DEFAULT_RESOLUTION, uncertainty_mm: float = 5.0, exact_within_mm: float | None = None
) -> tuple[Resectogram, ...]:
    """One :class:`Resectogram` per resection of a plan.

    Parameters
    ----------
    plan : ResectionPlan
        Evaluated or not; its vessel contacts are used when it has one resection and is
        evaluated, otherwise they are computed (:func:`liverplan.stages.margins.vessel_contacts`).
    case : Case
        The case of the plan (liver, tumours, vessels; LPS mm).
    resolution : (int, int)
        Samples (n_u, n_v) of the parameter square, each 8 to 1024.
    uncertainty_mm : float
        Width of the yellow band above ``plan.parameters.margin_threshold_mm``.
    exact_within_mm : float, optional
        See :func:`surface_resectogram` (None: every distance exact).

    Returns
    -------
    tuple of Resectogram.

    Raises
    ------
    InputError
        No tumour, a surface with no part inside the liver, bad resolution.
    """
    listed = list(resections(plan))
    threshold = float(plan.parameters.margin_threshold_mm)
    maps = []
    for name, surface, mesh in listed:
        if surface is None:
            raise InputError(f"{name} has no parametric surface, only a mesh: a resectogram needs its (u, v)")
        contacts = plan.vessel_contacts if (len(listed) == 1 and plan.evaluated) else None
        if mesh is None:
            mesh = surface.mesh(resolution=plan.parameters.mesh_resolution)
        maps.append(
            surface_resectogram(
                surface, case, name=name, mesh=mesh, contacts=contacts, threshold_mm=threshold,
                uncertainty_mm=uncertainty_mm, resolution=resolution, exact_within_mm=exact_within_mm,
            )
        )
    return tuple(maps)


def surface_resectogram(
    surface,
    case,
    *,
    name: str = "resection 1",
    mesh: vtkPolyData | None = None,
    contacts=None,
    threshold_mm: float = 10.0,
    uncertainty_mm: float = 5.0,
    resolution=DEFAULT_RESOLUTION,
    exact_within_mm: float | None = None,
) -> Resectogram:
    """The resectogram of one surface (see :func:`resectogram`).

    Parameters
    ----------
    surface : BezierSurface or BSplineSurface
    case : Case
    mesh : vtkPolyData, optional
        The surface's mesh (with its skirt) from which vessel crossings are found when
        ``contacts`` is None (default: ``surface.mesh()``).
    contacts : sequence of VesselContact, optional
        The crossings to place (default: :func:`~liverplan.stages.margins.vessel_contacts` of the
        mesh's in-liver part).
    threshold_mm, uncertainty_mm : float
        Colour steps.
    resolution : (int, int)
    exact_within_mm : float, optional
        Distances are exact within this of each tumour and vessel, and within a grid edge
        of the liver surface; farther ones are that value with the right sign (a lower
        bound of their size), which is much faster on large vessel trees. None: exact
        everywhere.
    """
    from ..stages.margins import in_liver_part, vessel_contacts

    n_u, n_v = _resolution(resolution)
    threshold_mm, uncertainty_mm = float(threshold_mm), float(uncertainty_mm)
    if not (np.isfinite(threshold_mm) and threshold_mm >= 0 and np.isfinite(uncertainty_mm) and uncertainty_mm >= 0):
        raise InputError("the margin threshold and the uncertainty band must be non-negative numbers of mm")
    if not case.tumours:
        raise InputError(f"case {case.name!r} has no tumour: a resectogram shows distances to tumours")
    u, v = np.linspace(0.0, 1.0, n_u), np.linspace(0.0, 1.0, n_v)
    points = surface.evaluate(u, v, grid=True)
    flat = points.reshape(-1, 3)
    # Shared with the planning's distances (the same meshes): their locators are built once.
    liver = closed_surface(case.liver, "the liver surface")
    tumours = [closed_surface(t, f"tumour {k + 1}") for k, t in enumerate(case.tumours)]
    vessels = {str(k): closed_surface(m, f"the {k} vessel") for k, m in case.vessels.items()}
    if exact_within_mm is not None and not float(exact_within_mm) > 0:
        raise InputError(f"exact_within_mm must be a positive number of mm or None, got {exact_within_mm!r}")
    triangles = grid_triangles(n_u, n_v)
    # The neighbours' sign rule of signed_near needs a band of at least one grid edge.
    band = None if exact_within_mm is None else max(float(exact_within_mm), longest_edge_of(flat, triangles))

    def signed(solid, within=band):
        return exact_signed(solid.distance, flat) if within is None else signed_near(solid, flat, within, triangles)

    # The liver's map serves its sign and its zero line: exact within a grid edge is enough.
    liver_mm = signed(liver, None if band is None else longest_edge_of(flat, triangles)).reshape(n_u, n_v)
    per_tumour = np.stack([signed(t) for t in tumours])
    tumour_index = np.argmin(per_tumour, axis=0)
    tumour_mm = per_tumour[tumour_index, np.arange(len(flat))].reshape(n_u, n_v)
    vessel_mm = {k: signed(s).reshape(n_u, n_v) for k, s in vessels.items()}
    in_liver = liver_mm <= 0
    if not in_liver.any():
        raise InputError(f"{name}: the resection surface has no part inside the liver: nothing to map")
    cell = np.array([1.0 / (n_u - 1), 1.0 / (n_v - 1)])

    def margin_objective(samples):
        values = np.min([exact_signed(t.distance, samples) for t in tumours], axis=0)
        return np.where(exact_signed(liver.distance, samples) <= 0, values, np.inf)

    first = np.unravel_index(np.argmin(np.where(in_liver, tumour_mm, np.inf)), in_liver.shape)
    min_uv, min_mm, min_point = _refine(surface, margin_objective, (u[first[0]], v[first[1]]), cell)
    nearest = int(np.argmin([exact_signed(t.distance, min_point[None])[0] for t in tumours]))
    if contacts is None and vessels:
        contacts = vessel_contacts(in_liver_part(mesh if mesh is not None else surface.mesh(), case.liver), case.vessels)
    crossings = _place_crossings(surface, flat, (u, v), cell, contacts or ())
    return Resectogram(
        name=str(name),
        u=_frozen(u),
        v=_frozen(v),
        points_mm=_frozen(points),
        tumour_mm=_frozen(tumour_mm),
        tumour_index=_frozen(tumour_index.reshape(n_u, n_v)),
        vessel_mm={k: _frozen(a) for k, a in vessel_mm.items()},
        liver_mm=_frozen(liver_mm),
        in_liver=_frozen(in_liver),
        outline_uv=tuple(_frozen(line) for line in _zero_lines(liver_mm, u, v)),
        crossings=crossings,
        min_margin_mm=float(min_mm),
        min_uv=_frozen(min_uv),
        min_on_surface_mm=_frozen(min_point),
        min_on_tumour_mm=_frozen(tumours[nearest].closest_point(min_point)),
        min_tumour_index=nearest,
        threshold_mm=threshold_mm,
        uncertainty_mm=uncertainty_mm,
    )


def _resolution(resolution) -> tuple[int, int]:
    try:
        n_u, n_v = (int(r) for r in resolution)
    except (TypeError, ValueError):
        raise InputError(f"resolution must be two integers (n_u, n_v), got {resolution!r}") from None
    if not (8 <= n_u <= 1024 and 8 <= n_v <= 1024):
        raise InputError(f"resolution must be 8 to 1024 samples per direction, got {n_u} x {n_v}")
    return n_u, n_v


def _frozen(array) -> np.ndarray:
    array = np.array(array)
    array.setflags(write=False)
    return array


def _refine(surface, objective, start, cell, *, levels: int = 7, samples: int = 9):
    """Minimise ``objective(S(u, v))`` near ``start`` by zooming sample grids (vectorised).

    Each level samples ``samples x samples`` parameters over the current half-width (first
    one grid cell) and shrinks it fourfold round the best: seven levels reach 1/16000 of a
    cell. Returns (uv, value, point).
    """
    best = np.array(start, dtype=np.float64)
    best_point = surface.evaluate(best[0], best[1])
    best_value = float(objective(best_point[None])[0])
    half = np.asarray(cell, dtype=np.float64)
    offsets = np.linspace(-1.0, 1.0, samples)
    for _ in range(levels):
        uu = np.clip(best[0] + half[0] * offsets, 0.0, 1.0)
        vv = np.clip(best[1] + half[1] * offsets, 0.0, 1.0)
        grid_u, grid_v = (g.ravel() for g in np.meshgrid(uu, vv, indexing="ij"))
        candidates = surface.evaluate(grid_u, grid_v)
        values = objective(candidates)
        k = int(np.argmin(values))
        if values[k] < best_value:
            best, best_value, best_point = np.array([grid_u[k], grid_v[k]]), float(values[k]), candidates[k]
        half = half * 2.0 / (samples - 1)
    return best, best_value, np.asarray(best_point, dtype=np.float64)


def _place_crossings(surface, flat: np.ndarray, axes, cell, contacts) -> tuple[Crossing, ...]:
    """Each contact at the patch point nearest its centre (a KD-tree, then refined)."""
    if not contacts:
        return ()
    u, v = axes
    tree = cKDTree(flat)
    placed = []
    for contact in contacts:
        centre = np.asarray(contact.centre_mm, dtype=np.float64)
        _, k = tree.query(centre)
        i, j = divmod(int(k), len(v))

        def offset(samples, centre=centre):
            return np.linalg.norm(samples - centre, axis=1)

        uv, distance, _ = _refine(surface, offset, (u[i], v[j]), cell)
        on_border = bool(np.min([uv[0], 1.0 - uv[0], uv[1], 1.0 - uv[1]]) <= 1e-9)
        placed.append(
            Crossing(
                vessel=str(contact.vessel),
                index=int(contact.index),
                calibre_mm=float(contact.calibre_mm),
                area_mm2=float(contact.area_mm2),
                centre_mm=_frozen(centre),
                uv=_frozen(uv),
                offset_mm=float(distance),
                on_skirt=on_border and distance > _SKIRT_OFFSET_MM,
            )
        )
    return tuple(placed)


def _zero_lines(values: np.ndarray, u: np.ndarray, v: np.ndarray) -> list[np.ndarray]:
    """Polylines (k, 2) in (u, v) where the sampled values cross 0 (marching squares)."""
    image = vtkImageData()
    image.SetDimensions(len(u), len(v), 1)
    image.SetSpacing(u[1] - u[0], v[1] - v[0], 1.0)
    # VTK's point index is i + j * n_u: u varies fastest.
    scalars = numpy_support.numpy_to_vtk(np.ascontiguousarray(values.T).ravel(), deep=True)
    image.GetPointData().SetScalars(scalars)
    contour = vtkContourFilter()
    contour.SetInputData(image)
    contour.SetValue(0, 0.0)
    stripper = vtkStripper()
    stripper.SetInputConnection(contour.GetOutputPort())
    stripper.JoinContiguousSegmentsOn()
    stripper.Update()
    output = stripper.GetOutput()
    if output.GetNumberOfPoints() == 0:
        return []
    coordinates = points_of(output)[:, :2]
    lines = output.GetLines()
    offsets = numpy_support.vtk_to_numpy(lines.GetOffsetsArray()).astype(np.int64)
    connectivity = numpy_support.vtk_to_numpy(lines.GetConnectivityArray()).astype(np.int64)
    return [coordinates[connectivity[a:b]] for a, b in zip(offsets[:-1], offsets[1:]) if b - a >= 2]


class _CallableModule(types.ModuleType):
    """``lp.resectogram(plan, case)`` is :func:`resectogram`; the module stays a module."""

    def __call__(self, *args, **kwargs):
        return resectogram(*args, **kwargs)


sys.modules[__name__].__class__ = _CallableModule
