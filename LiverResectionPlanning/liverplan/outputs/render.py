"""Offscreen VTK renders of a resection plan (PNG bytes).

A scene shows the liver translucent (its resected part highlighted), the tumours, the
vessels, the contour, the closest tumour-surface point pair and the resection surface cut
to the liver (:func:`visible_surfaces`), coloured by its distance to the tumours (the
point array ``DistanceToTumour_mm``): red below the safety-margin threshold, yellow in an
uncertainty band above it, green beyond (METHOD.md 6).

Which OpenGL window class renders here is :mod:`liverplan.outputs.opengl`'s business (a probe
in a subprocess, cached per process and on disk); its functions are re-exported here.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

import numpy as np
import SimpleITK as sitk
import vtkmodules.vtkInteractionStyle  # noqa: F401  (its object-factory overrides)
import vtkmodules.vtkRenderingFreeType  # noqa: F401  (its object-factory overrides)
import vtkmodules.vtkRenderingOpenGL2  # noqa: F401  (its object-factory overrides)
from vtkmodules.util import numpy_support
from vtkmodules.vtkCommonCore import vtkDoubleArray
from vtkmodules.vtkCommonDataModel import vtkPolyData
from vtkmodules.vtkFiltersCore import vtkClipPolyData, vtkImplicitPolyDataDistance, vtkPolyDataNormals
from vtkmodules.vtkFiltersSources import vtkSphereSource
from vtkmodules.vtkIOImage import vtkPNGWriter
from vtkmodules.vtkRenderingCore import (
    vtkActor,
    vtkColorTransferFunction,
    vtkPolyDataMapper,
    vtkRenderer,
    vtkRenderWindow,
    vtkWindowToImageFilter,
)

from ..cases.case import Case
from ..errors import InputError, LiverPlanError
from ..stages.margins import margin_colours
from .opengl import (  # noqa: F401  (the probe's internals stay reachable from here)
    _backend_cache,
    _cache_key,
    _probe,
    new_window,
    opengl_available,
    opengl_backend,
)

__all__ = [
    "VIEWS",
    "DISTANCE_ARRAY",
    "opengl_available",
    "opengl_backend",
    "margin_colours",
    "margin_colour_function",
    "render_views",
    "visible_surfaces",
]

log = logging.getLogger(__name__)

DISTANCE_ARRAY = "DistanceToTumour_mm"

#: view name -> (unit vector from the focal point to the camera, view-up), LPS.
#: Anterior: the camera in front of the patient (-y), patient's right on the image's left.
#: "resection" (None here) faces the resection surface from the remnant side, wherever the
#: cut lies (a fixed view may see the surface edge-on).
VIEWS = {
    "resection": None,
    "anterior": ((0.0, -1.0, 0.0), (0.0, 0.0, 1.0)),
    "posterior": ((0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
    "superior": ((0.0, 0.0, 1.0), (0.0, -1.0, 0.0)),
    "inferior": ((0.0, 0.0, -1.0), (0.0, -1.0, 0.0)),
    "left": ((1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
    "right": ((-1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
}

# Hues chosen away from the margin map's red, yellow and green, so the map reads at a glance.
_LIVER_RGB = (0.86, 0.66, 0.58)
_RESECTED_RGB = (0.2, 0.72, 0.82)
_TUMOUR_RGB = (0.66, 0.22, 0.74)
_CONTOUR_RGB = (0.12, 0.12, 0.14)
_PAIR_RGB = (0.98, 0.98, 0.98)
_VESSEL_RGB = {"portal": (0.3, 0.42, 0.95), "hepatic": (0.2, 0.2, 0.62)}
_OTHER_VESSEL_RGB = (0.45, 0.5, 0.7)
_BACKGROUND_RGB = (1.0, 1.0, 1.0)

def margin_colour_function(
    threshold_mm: float, uncertainty_mm: float = 5.0
) -> tuple[vtkColorTransferFunction, tuple[float, float]]:
    """Step colour map of the distance to the tumour, and the scalar range to map over.

    Steps at 0 (inside a tumour below), ``threshold`` and ``threshold + uncertainty``, in the
    colours of :func:`margin_colours`. The function spans only a few times the band: the
    mapper samples it into a colour texture over its range, and a range of +-1e6 mm would
    leave one texel for the whole surface.

    Parameters
    ----------
    threshold_mm : float
        Safety margin, mm.
    uncertainty_mm : float
        Width of the yellow band, mm.

    Returns
    -------
    (vtkColorTransferFunction, (low, high)) : the steps, clamped outside ``[low, high]``.
    """
    colours = margin_colours(threshold_mm, uncertainty_mm)
    band_end = threshold_mm + uncertainty_mm
    high = max(2.0 * band_end, 1.0)
    low = -0.25 * high
    step = 1e-6 * high
    function = vtkColorTransferFunction()
    nodes = [(low, "inside"), (-step, "inside")]
    if threshold_mm > 0:
        nodes += [(0.0, "below"), (threshold_mm - step, "below")]
    if uncertainty_mm > 0:
        nodes += [(threshold_mm, "band"), (band_end - step, "band")]
    nodes += [(band_end, "above"), (high, "above")]
    for value, band in nodes:
        function.AddRGBPoint(value, *colours[band])
    function.ClampingOn()
    return function, (low, high)


def _with_normals(polydata: vtkPolyData) -> vtkPolyData:
    if polydata.GetPointData().GetNormals() is not None:
        return polydata
    normals = vtkPolyDataNormals()
    normals.SetInputData(polydata)
    normals.SplittingOff()
    normals.Update()
    return normals.GetOutput()


def _surface_with_distances(plan, case: Case, surface=None, mesh=None) -> vtkPolyData | None:
    """A resection's surface mesh with its distance array (meshed again for a loaded plan);
    by default the plan's own."""
    if surface is None and mesh is None:
        surface, mesh = plan.surface, plan.surface_mesh
    if mesh is not None and mesh.GetPointData().GetArray(DISTANCE_ARRAY) is not None:
        return mesh
    if surface is None or not case.tumours:
        return mesh
    from ..stages.margins import margin_map

    if mesh is None:
        mesh = surface.mesh(resolution=plan.parameters.mesh_resolution)
    return margin_map(mesh, case.tumours, threshold_mm=float(plan.parameters.margin_threshold_mm))


def visible_surfaces(plan, case: Case) -> list[vtkPolyData]:
    """What the renders draw of each resection: its surface clipped to the liver.

    The mesh (with its extension skirt, coloured by ``DistanceToTumour_mm``) is cut along
    the liver surface by the liver's exact signed distance (the part that
    :func:`liverplan.stages.margins.in_liver_part` gives margins and vessel contacts to
    measure, but cut on the liver itself: :func:`clip_to_inside`), so the skirt and any
    patch outside the parenchyma are hidden. A resection with no part inside the liver
    draws nothing (its margins say so).
    """
    from .resectogram import resections

    shown = []
    for name, surface, mesh in resections(plan):
        full = _surface_with_distances(plan, case, surface, mesh)
        if full is None or not full.GetNumberOfCells():
            continue
        part = clip_to_inside(full, case.liver)
        if part.GetNumberOfCells():
            shown.append(part)
        else:
            log.warning("%s is not drawn: the resection surface has no part inside the liver", name)
    return shown


def _inside(solid, points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Which mesh vertices lie inside a closed surface, with few exact distances.

    A vertex farther from the surface than its longest edge (the KD-tree's lower bound
    says so) has no edge that crosses the surface, so it shares its side with all its
    neighbours: sides spread over such edges, and only the vertices near the surface (and
    one per remaining far component) are evaluated exactly. Each vertex is judged by its
    own edges: the skirt's long ones do not make the whole fine patch exact.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    from ..kernels.distance import exact_signed, unique_edges

    edges = unique_edges(triangles)
    length = np.linalg.norm(points[edges[:, 1]] - points[edges[:, 0]], axis=1)
    reach = np.zeros(len(points))
    np.maximum.at(reach, edges[:, 0], length)
    np.maximum.at(reach, edges[:, 1], length)
    reach = reach * (1 + 1e-9) + 1e-9
    lower, _ = solid.bounds(points, beyond=float(reach.max()))
    near = lower <= reach
    side = np.zeros(len(points))
    side[near] = exact_signed(solid.distance, points[near])
    spreading = edges[~near[edges[:, 0]] | ~near[edges[:, 1]]]
    n = len(points)
    graph = coo_matrix((np.ones(len(spreading)), (spreading[:, 0], spreading[:, 1])), shape=(n, n))
    _, component = connected_components(graph, directed=False)
    known = np.full(component.max() + 1, np.nan)
    known[component[near]] = side[near]
    missing = np.flatnonzero(np.isnan(known))
    if len(missing):
        first = np.full(len(known), -1)
        first[component[::-1]] = np.arange(n)[::-1]
        known[missing] = exact_signed(solid.distance, points[first[missing]])
    inside = known[component] <= 0
    inside[near] = side[near] <= 0
    return inside


def clip_to_inside(mesh: vtkPolyData, closed: vtkPolyData, *, steps: int = 12) -> vtkPolyData:
    """The part of a triangle mesh inside a closed surface, cut on the surface itself.

    A linear clip puts the cut where the distance interpolated along an edge is 0, which
    on the skirt's long edges can lie millimetres outside the liver. Here each crossing
    edge is bisected on the exact signed distance (``steps`` halvings: a 24 mm skirt edge
    to 6 um, a 1 mm patch edge to 0.25 um), and the cut point taken on its inner end, so
    every vertex of the result lies inside or on the closed surface. Which vertices are
    inside is decided with few exact distances (:func:`_inside`). Point arrays are
    interpolated along the edges.
    """
    from ..kernels.distance import closed_surface, exact_signed
    from ..kernels.geometry import points_of, polydata_from_arrays, triangles_of

    points, triangles = points_of(mesh), triangles_of(mesh)
    solid = closed_surface(closed, "the liver surface")  # the planning's locators, when it built them
    inside = _inside(solid, points, triangles)
    count = inside[triangles].sum(axis=1)
    mixed = triangles[(count == 1) | (count == 2)]
    # Rotate each mixed triangle so its odd corner (the lone inside or outside one) is first.
    odd = np.argmax(inside[mixed] == (inside[mixed].sum(axis=1, keepdims=True) == 1), axis=1)
    mixed = mixed[np.arange(len(mixed))[:, None], (odd[:, None] + np.arange(3)) % 3]
    lone_inside = inside[mixed[:, 0]]
    pairs = np.concatenate([mixed[:, [0, 1]], mixed[:, [0, 2]]])
    edges, where = np.unique(np.sort(pairs, axis=1), axis=0, return_inverse=True)
    start = np.where(inside[edges[:, 0]], edges[:, 0], edges[:, 1])  # the inside end
    end = np.where(inside[edges[:, 0]], edges[:, 1], edges[:, 0])
    low, high = np.zeros(len(edges)), np.ones(len(edges))
    for _ in range(steps if len(edges) else 0):
        middle = 0.5 * (low + high)
        inner = exact_signed(solid.distance, points[start] + middle[:, None] * (points[end] - points[start])) <= 0
        low, high = np.where(inner, middle, low), np.where(inner, high, middle)
    cut = len(points) + where.reshape(2, -1)  # new point of edge (0, 1) and of edge (0, 2)
    a, b, c = mixed[:, 0], mixed[:, 1], mixed[:, 2]
    one = np.stack([a, cut[0], cut[1]], axis=1)[lone_inside]
    two = np.concatenate(
        [np.stack([cut[0], b, c], axis=1)[~lone_inside], np.stack([cut[0], c, cut[1]], axis=1)[~lone_inside]]
    )
    kept = np.concatenate([triangles[count == 3], one, two]).astype(np.int64)
    weights = low[:, None]

    def extended(values: np.ndarray) -> np.ndarray:
        values = values.reshape(len(points), -1)
        return np.vstack([values, (1.0 - weights) * values[start] + weights * values[end]])

    used, remapped = np.unique(kept, return_inverse=True)
    result = polydata_from_arrays(extended(points)[used], remapped.reshape(-1, 3))
    source, target = mesh.GetPointData(), result.GetPointData()
    for index in range(source.GetNumberOfArrays()):
        array = source.GetArray(index)
        if array is None or array.GetName() is None:
            continue
        values = numpy_support.vtk_to_numpy(array).astype(np.float64)
        new = numpy_support.numpy_to_vtk(np.ascontiguousarray(extended(values)[used].reshape((-1,) + values.shape[1:])), deep=True)
        new.SetName(array.GetName())
        target.AddArray(new)
    if target.GetArray("Normals") is not None:
        target.SetNormals(target.GetArray("Normals"))
    if target.GetArray("TCoords") is not None:
        target.SetTCoords(target.GetArray("TCoords"))
    return result


def _resected_side(
    plan, case: Case, points: np.ndarray, surface: vtkPolyData | None
) -> np.ndarray | None:
    """Per liver point: positive on the resected side, negative on the remnant side.

    From the plan's masks when it has them (the volumetry's own answer); otherwise the signed
    distance to the resection surface, oriented so the tumours lie on the positive side.
    """
    from ..kernels.geometry import centre_of_mass, physical_to_index

    volumetry = plan.volumetry
    resected = getattr(volumetry, "resected_mask", None)
    remnant = getattr(volumetry, "remnant_mask", None)
    if resected is not None and remnant is not None:
        from scipy import ndimage

        # A smoothed two-sided indicator: surface points lie up to a voxel outside the
        # parenchyma, where both masks are zero; the blur reaches them with the right sign.
        # The blur is linear (one pass over inside - outside) and reaches 4 voxels
        # (truncate 4 x sigma 1): only the box of the points, grown by that reach, is
        # blurred; the values at the points are those of the whole image's blur.
        zyx = physical_to_index(resected, points)[:, ::-1]
        shape = np.array(sitk.GetArrayViewFromImage(resected).shape)
        reach = 5
        low = np.clip(np.floor(zyx.min(axis=0)).astype(np.int64) - reach, 0, shape)
        high = np.clip(np.ceil(zyx.max(axis=0)).astype(np.int64) + reach + 1, low, shape)
        box = tuple(slice(a, b) for a, b in zip(low, high))
        field = _blur_near(sitk.GetArrayViewFromImage(resected)[box], sitk.GetArrayViewFromImage(remnant)[box], zyx - low)
        return ndimage.map_coordinates(field, (zyx - low).T, order=1, mode="nearest")
    if surface is None or not case.tumours:
        return None
    distance = vtkImplicitPolyDataDistance()
    distance.SetInput(surface)

    def signed(samples: np.ndarray) -> np.ndarray:
        values = vtkDoubleArray()
        distance.FunctionValue(numpy_support.numpy_to_vtk(np.ascontiguousarray(samples), deep=True), values)
        return numpy_support.vtk_to_numpy(values).copy()

    tumour_side = np.sign(np.sum(signed(np.array([centre_of_mass(t) for t in case.tumours]))))
    return signed(points) * (tumour_side if tumour_side != 0 else 1.0)


def _blur_near(resected: np.ndarray, remnant: np.ndarray, zyx: np.ndarray, *, slab: int = 32) -> np.ndarray:
    """``gaussian_filter((resected > 0) - (remnant > 0), 1, truncate=4)`` (float32) where
    linear interpolation at the points ``zyx`` (voxel coordinates) reads it; zero elsewhere.

    A slab of ``slab`` slices at a time, cut to the (y, x) box of the voxels its points read,
    grown by the filter's reach (4) on every side: each value is the same 9-tap sums of the
    same inputs as the whole box's, in the same order, so the field read is the same to the
    bit; the liver's surface points need a shell, not the liver's whole box. The -1/0/1
    indicator is one byte a voxel (the filter reads each line into doubles whatever the type).
    """
    from scipy import ndimage

    field = np.zeros(resected.shape, np.float32)  # pages never written stay unallocated
    base = np.floor(zyx).astype(np.int64)
    base = base[np.argsort(base[:, 0], kind="stable")]
    n = np.array(resected.shape)
    for z0 in range(0, n[0], slab):
        z1 = min(z0 + slab, n[0])
        # Points reading a slice of [z0, z1): their floor is in [z0 - 1, z1 - 1].
        first, last = np.searchsorted(base[:, 0], [z0 - 1, z1], side="left")
        if first == last:
            continue
        lo = np.concatenate([[z0], np.maximum(base[first:last, 1:].min(axis=0), 0)])
        hi = np.concatenate([[z1], np.minimum(base[first:last, 1:].max(axis=0) + 2, n[1:])])
        start, stop = np.maximum(lo - 4, 0), np.minimum(hi + 4, n)
        part = tuple(slice(a, b) for a, b in zip(start, stop))
        indicator = (resected[part] > 0).view(np.int8)
        np.subtract(indicator, (remnant[part] > 0).view(np.int8), out=indicator)
        blurred = ndimage.gaussian_filter(indicator, 1.0, truncate=4.0, output=np.float32)
        field[tuple(slice(a, b) for a, b in zip(lo, hi))] = blurred[tuple(slice(a - s, b - s) for a, b, s in zip(lo, hi, start))]
    return field


def _split_liver(plan, case: Case, surface) -> tuple[vtkPolyData, vtkPolyData | None]:
    """(remnant part, resected part) of the liver surface; (liver, None) when unknown."""
    from ..kernels.geometry import points_of

    liver = _with_normals(case.liver)
    side = _resected_side(plan, case, points_of(liver), surface)
    if side is None:
        return liver, None
    marked = vtkPolyData()
    marked.ShallowCopy(liver)
    marked.GetPointData().SetScalars(numpy_support.numpy_to_vtk(side.astype(np.float64), deep=True))
    clip = vtkClipPolyData()
    clip.SetInputData(marked)
    clip.SetValue(0.0)
    clip.GenerateClippedOutputOn()
    clip.Update()
    resected, remnant = vtkPolyData(), vtkPolyData()
    resected.ShallowCopy(clip.GetOutput())
    remnant.ShallowCopy(clip.GetClippedOutput())
    return remnant, (resected if resected.GetNumberOfCells() else None)


def _actor(polydata, rgb, *, opacity: float = 1.0, specular: float = 0.15) -> vtkActor:
    mapper = vtkPolyDataMapper()
    mapper.SetInputData(polydata)
    mapper.ScalarVisibilityOff()
    actor = vtkActor()
    actor.SetMapper(mapper)
    prop = actor.GetProperty()
    prop.SetColor(*rgb)
    prop.SetOpacity(opacity)
    prop.SetSpecular(specular)
    prop.SetSpecularPower(20.0)
    return actor


def _surface_actor(surface, threshold_mm: float, uncertainty_mm: float) -> vtkActor:
    function, scalar_range = margin_colour_function(threshold_mm, uncertainty_mm)
    mapper = vtkPolyDataMapper()
    mapper.SetInputData(surface)
    mapper.SetScalarModeToUsePointFieldData()
    mapper.SelectColorArray(DISTANCE_ARRAY)
    mapper.SetColorModeToMapScalars()
    mapper.SetLookupTable(function)
    mapper.UseLookupTableScalarRangeOff()
    mapper.SetScalarRange(*scalar_range)
    # Interpolating distances (not colours) keeps the band edges where they belong.
    mapper.InterpolateScalarsBeforeMappingOn()
    mapper.ScalarVisibilityOn()
    actor = vtkActor()
    actor.SetMapper(mapper)
    actor.GetProperty().SetAmbient(0.25)
    actor.GetProperty().SetDiffuse(0.8)
    actor.GetProperty().SetSpecular(0.0)
    return actor


def _contour_actor(points: np.ndarray) -> vtkActor:
    from ..kernels.geometry import polydata_from_arrays

    closed = np.append(np.arange(len(points)), 0)
    line = polydata_from_arrays(points, lines=[closed])
    actor = _actor(line, _CONTOUR_RGB, specular=0.0)
    actor.GetProperty().SetLineWidth(3.0)
    actor.GetProperty().SetLighting(False)
    return actor


def _pair_actors(on_surface, on_tumour) -> list[vtkActor]:
    """The closest surface-tumour point pair: a black segment with a ball at each end."""
    from ..kernels.geometry import polydata_from_arrays

    ends = np.array([on_surface, on_tumour], dtype=np.float64)
    segment = _actor(polydata_from_arrays(ends, lines=[np.array([0, 1])]), _CONTOUR_RGB, specular=0.0)
    segment.GetProperty().SetLineWidth(4.0)
    segment.GetProperty().SetLighting(False)
    actors = [segment]
    for point in ends:
        ball = vtkSphereSource()
        ball.SetCenter(*point)
        ball.SetRadius(1.5)
        ball.SetThetaResolution(16)
        ball.SetPhiResolution(12)
        ball.Update()
        actors.append(_actor(ball.GetOutput(), _PAIR_RGB))
    return actors


def _validated_views(views: Sequence[str], size) -> tuple[list[str], tuple[int, int]]:
    names = [views] if isinstance(views, str) else list(views)
    unknown = [name for name in names if name not in VIEWS]
    if not names or unknown:
        raise InputError(f"unknown view(s) {unknown or names}: choose among {', '.join(VIEWS)}")
    try:
        width, height = (int(s) for s in size)
    except (TypeError, ValueError):
        raise InputError(f"size must be (width, height) in pixels, got {size!r}") from None
    if not (16 <= width <= 4096 and 16 <= height <= 4096):
        raise InputError(f"image size must be 16 to 4096 pixels per side, got {width} x {height}")
    return names, (width, height)


def render_views(
    plan,
    case: Case,
    *,
    views: Sequence[str] = ("anterior", "superior"),
    size: tuple[int, int] = (800, 600),
    uncertainty_mm: float = 5.0,
) -> dict[str, bytes]:
    """Offscreen renders of a plan, one PNG per view.

    Parameters
    ----------
    plan : ResectionPlan
        An evaluated plan; a loaded one is meshed again from its surface.
    case : Case
        The case the plan was made on (liver, tumours, vessels; LPS, mm).
    views : sequence of str
        Names in :data:`VIEWS` (camera directions in the patient frame; "resection" faces
        the resection surface).
    size : (width, height)
        Pixels of each image.
    uncertainty_mm : float
        Width of the yellow band above ``plan.parameters.margin_threshold_mm``.

    Returns
    -------
    dict view name -> PNG bytes (RGB, 8 bit), in the order of ``views``.

    Raises
    ------
    InputError
        Unknown view or bad size.
    LiverPlanError
        No OpenGL library for offscreen rendering (see :func:`opengl_available`).
    """
    names, (width, height) = _validated_views(views, size)
    backend = opengl_backend()
    if backend is None:
        raise LiverPlanError(
            "offscreen rendering needs an OpenGL library (EGL or OSMesa) and none works here: "
            "install libegl1 and libgl1-mesa-dri (or libosmesa6), or make the report without renders"
        )
    threshold = float(plan.parameters.margin_threshold_mm)
    surface = _surface_with_distances(plan, case)
    remnant, resected = _split_liver(plan, case, surface)
    shown = visible_surfaces(plan, case)

    renderer = vtkRenderer()
    renderer.SetBackground(*_BACKGROUND_RGB)
    renderer.SetUseDepthPeeling(1)
    renderer.SetMaximumNumberOfPeels(12)
    renderer.SetOcclusionRatio(0.0)
    renderer.AddActor(_actor(remnant, _LIVER_RGB, opacity=0.22, specular=0.05))
    if resected is not None:
        renderer.AddActor(_actor(resected, _RESECTED_RGB, opacity=0.3, specular=0.05))
    for tumour in case.tumours:
        renderer.AddActor(_actor(_with_normals(tumour), _TUMOUR_RGB))
    for name, vessel in case.vessels.items():
        renderer.AddActor(_actor(_with_normals(vessel), _VESSEL_RGB.get(name, _OTHER_VESSEL_RGB)))
    for part in shown:
        if part.GetPointData().GetArray(DISTANCE_ARRAY) is not None:
            renderer.AddActor(_surface_actor(part, threshold, uncertainty_mm))
        else:
            renderer.AddActor(_actor(part, (0.6, 0.6, 0.6)))
    for margin in plan.margins:
        for actor in _pair_actors(margin.closest_on_surface, margin.closest_on_tumour):
            renderer.AddActor(actor)
    if plan.contour_points is not None and len(plan.contour_points) > 1:
        renderer.AddActor(_contour_actor(np.asarray(plan.contour_points, dtype=np.float64)))

    window = new_window(backend)
    window.SetOffScreenRendering(1)
    window.SetMultiSamples(0)  # depth peeling needs a single-sample buffer
    window.SetAlphaBitPlanes(1)
    window.SetSize(width, height)
    window.AddRenderer(renderer)
    bounds = case.liver.GetBounds()
    centre = np.array([(bounds[0] + bounds[1]) / 2, (bounds[2] + bounds[3]) / 2, (bounds[4] + bounds[5]) / 2])
    images: dict[str, bytes] = {}
    try:
        for name in names:
            towards_camera, view_up = VIEWS[name] or _facing_surface(shown[0] if shown else surface, case)
            camera = renderer.GetActiveCamera()
            camera.SetFocalPoint(*centre)
            camera.SetPosition(*(centre + np.asarray(towards_camera)))
            camera.SetViewUp(*view_up)
            renderer.ResetCamera(bounds)
            camera.Zoom(1.25)
            renderer.ResetCameraClippingRange()
            window.Render()
            images[name] = _png_bytes(window)
    finally:
        window.Finalize()
    return images


def _facing_surface(surface, case: Case) -> tuple[np.ndarray, np.ndarray]:
    """Camera direction facing the resection surface from the side away from the tumours.

    The mean normal of the surface (area weighted by the triangle normals), signed so the
    camera sits on the remnant side; up is the superior axis (+z, LPS) made orthogonal.
    """
    from ..kernels.geometry import centre_of_mass, points_of, triangles_of

    anterior = tuple(np.array(v) for v in VIEWS["anterior"])
    if surface is None or not surface.GetNumberOfCells():
        return anterior
    points = points_of(surface)
    corners = points[triangles_of(surface)]
    normal = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]).sum(axis=0)
    if np.linalg.norm(normal) < 1e-12:
        return anterior
    normal /= np.linalg.norm(normal)
    if case.tumours:
        tumour = np.mean([centre_of_mass(t) for t in case.tumours], axis=0)
        if np.dot(points.mean(axis=0) - tumour, normal) < 0:
            normal = -normal
    up = np.array([0.0, 0.0, 1.0])
    if abs(np.dot(up, normal)) > 0.95:
        up = np.array([0.0, -1.0, 0.0])
    up = up - np.dot(up, normal) * normal
    return normal, up / np.linalg.norm(up)


def _png_bytes(window: vtkRenderWindow) -> bytes:
    grab = vtkWindowToImageFilter()
    grab.SetInput(window)
    grab.SetInputBufferTypeToRGB()
    grab.ReadFrontBufferOff()
    grab.ShouldRerenderOff()  # the caller has just rendered: read those pixels, do not draw again
    grab.Update()
    writer = vtkPNGWriter()
    writer.SetInputData(grab.GetOutput())
    writer.WriteToMemoryOn()
    writer.Write()
    return numpy_support.vtk_to_numpy(writer.GetResult()).tobytes()
