"""Synthetic patients with exact, analytic ground truth.

Every phantom is a :class:`liverplan.Case` whose ``truth`` holds the analytic values
(volumes in ml, centres and radii in mm), with a mesh and a labelmap in one world frame
(LPS). The labelmap's grid can have any origin, anisotropic spacing and oblique
direction, so frame handling is tested against exact numbers.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import SimpleITK as sitk
from vtkmodules.vtkCommonDataModel import vtkPolyData
from vtkmodules.vtkFiltersSources import vtkCylinderSource, vtkSphereSource

from ..errors import InputError
from ..kernels.geometry import as_points, clean_triangulate, points_of, polydata_from_arrays, triangles_of
from .case import FIRST_TUMOUR_VALUE, LIVER_VALUE, Case

__all__ = [
    "ellipsoid_case",
    "liver_like_case",
    "territory_case",
    "sphere_mesh",
    "cylinder_mesh",
    "DEFAULT_TUMOURS",
]

DEFAULT_TUMOURS = (((30.0, -15.0, 10.0), 15.0),)


def sphere_mesh(center, radius: float, *, resolution: int = 64, semi_axes=None) -> vtkPolyData:
    """Closed triangulated sphere (or axis-aligned ellipsoid with ``semi_axes``).

    ``resolution`` is the number of meridians; the number of parallels is half of it.
    Vertices lie exactly on the analytic surface; outward normals.
    """
    source = vtkSphereSource()
    source.SetRadius(1.0)
    source.SetThetaResolution(int(resolution))
    source.SetPhiResolution(max(8, int(resolution) // 2))
    source.LatLongTessellationOn()
    source.Update()
    unit = clean_triangulate(source.GetOutput())
    points = points_of(unit)
    points /= np.linalg.norm(points, axis=1, keepdims=True)
    scale = np.full(3, float(radius)) if semi_axes is None else np.asarray(semi_axes, dtype=np.float64)
    return polydata_from_arrays(points * scale + np.asarray(center, dtype=np.float64), triangles_of(unit))


def cylinder_mesh(start, end, radius: float, *, resolution: int = 32) -> vtkPolyData:
    """Closed capped cylinder (a straight vessel) from ``start`` to ``end``."""
    start, end = (np.asarray(p, dtype=np.float64) for p in (start, end))
    axis = end - start
    length = float(np.linalg.norm(axis))
    if length == 0:
        raise InputError("cylinder_mesh: start and end are the same point")
    source = vtkCylinderSource()
    source.SetRadius(radius)
    source.SetHeight(length)
    source.SetResolution(resolution)
    source.CappingOn()
    source.Update()
    mesh = clean_triangulate(source.GetOutput())
    points = points_of(mesh)  # axis along +y, centred at the origin
    direction = axis / length
    y = np.array([0.0, 1.0, 0.0])
    v = np.cross(y, direction)
    c = float(np.dot(y, direction))
    if np.linalg.norm(v) < 1e-12:
        rotation = np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    else:
        vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
        rotation = np.eye(3) + vx + vx @ vx / (1 + c)
    points = points @ rotation.T + (start + end) / 2
    return polydata_from_arrays(points, triangles_of(mesh))


def _grid(bounds_low, bounds_high, spacing, origin, direction, margin_mm) -> sitk.Image:
    """Image grid with the given spacing and direction covering a world-space box."""
    spacing = np.broadcast_to(np.asarray(spacing, dtype=np.float64), (3,)).copy()
    if np.any(spacing <= 0):
        raise InputError(f"spacing_mm must be positive, got {tuple(spacing)}")
    direction = np.eye(3) if direction is None else np.asarray(direction, dtype=np.float64).reshape(3, 3)
    if not np.allclose(direction.T @ direction, np.eye(3), atol=1e-9):
        raise InputError("direction must be an orthonormal 3x3 matrix (9 numbers, row major)")
    low, high = np.asarray(bounds_low) - margin_mm, np.asarray(bounds_high) + margin_mm
    corners = np.array([[x, y, z] for x in (low[0], high[0]) for y in (low[1], high[1]) for z in (low[2], high[2])])
    if origin is None:
        # Index coordinates of the box corners relative to the world origin.
        axis_coords = corners @ direction / spacing
        origin = direction @ (axis_coords.min(axis=0) * spacing)
    origin = np.asarray(origin, dtype=np.float64)
    index_coords = (corners - origin) @ direction / spacing
    if np.any(index_coords.min(axis=0) < -1e-6):
        raise InputError("origin_mm leaves part of the liver outside the image: move it")
    size = np.ceil(index_coords.max(axis=0)).astype(int) + 1
    image = sitk.Image([int(s) for s in size], sitk.sitkUInt8)
    image.SetSpacing(tuple(spacing))
    image.SetOrigin(tuple(origin))
    image.SetDirection(tuple(direction.ravel()))
    return image


def _voxel_centres(image: sitk.Image) -> np.ndarray:
    """Physical centres of every voxel, shaped (nz, ny, nx, 3)."""
    size = image.GetSize()
    k, j, i = np.meshgrid(*(np.arange(n, dtype=np.float64) for n in size[::-1]), indexing="ij")
    direction = np.array(image.GetDirection()).reshape(3, 3)
    matrix = direction @ np.diag(image.GetSpacing())
    index = np.stack([i, j, k], axis=-1)
    return index @ matrix.T + np.asarray(image.GetOrigin())


def _labelmap(image: sitk.Image, inside_liver: Callable, tumours) -> sitk.Image:
    centres = _voxel_centres(image)
    array = np.where(inside_liver(centres), LIVER_VALUE, 0).astype(np.uint8)
    for index, (centre, radius) in enumerate(tumours):
        inside = np.sum((centres - centre) ** 2, axis=-1) <= radius**2
        array[inside] = FIRST_TUMOUR_VALUE + index
    label = sitk.GetImageFromArray(array)
    label.CopyInformation(image)
    return label


def _tumour_list(tumours) -> list[tuple[np.ndarray, float]]:
    result = []
    for item in tumours:
        try:
            centre, radius = item
            centre = as_points(centre, "tumour centre")[0]
            radius = float(radius)
        except (TypeError, ValueError) as exc:
            raise InputError(f"tumours: expected ((x, y, z), radius) pairs, got {item!r}") from exc
        if radius <= 0:
            raise InputError(f"tumour radius must be positive, got {radius}")
        result.append((centre, radius))
    return result


def _truth(liver_ml: float, tumour_list, semi_axes: np.ndarray, center: np.ndarray) -> dict:
    """The analytic truth every phantom carries (volumes in ml, lengths in mm)."""
    return {
        "liver_ml": float(liver_ml),
        "tumour_ml": [float(4.0 / 3.0 * np.pi * r**3 / 1000.0) for _, r in tumour_list],
        "tumour_centres_mm": [c.copy() for c, _ in tumour_list],
        "tumour_radii_mm": [r for _, r in tumour_list],
        "semi_axes_mm": semi_axes.copy(),
        "center_mm": center.copy(),
    }


def _default_vessels(center: np.ndarray, semi_axes: np.ndarray) -> dict[str, vtkPolyData]:
    """Two straight vessels crossing the liver: a portal branch along x, a hepatic vein along z."""
    a, b, c = semi_axes
    portal = cylinder_mesh(center + [-1.1 * a, -0.3 * b, -0.2 * c], center + [1.1 * a, -0.3 * b, -0.2 * c], 5.0)
    hepatic = cylinder_mesh(center + [-0.4 * a, 0.2 * b, -1.1 * c], center + [-0.4 * a, 0.2 * b, 1.1 * c], 4.0)
    return {"portal": portal, "hepatic": hepatic}


def ellipsoid_case(
    semi_axes_mm: Sequence[float] = (90.0, 70.0, 60.0),
    tumours=DEFAULT_TUMOURS,
    *,
    center_mm: Sequence[float] = (0.0, 0.0, 0.0),
    spacing_mm=(1.0, 1.0, 1.0),
    origin_mm=None,
    direction=None,
    resolution: int = 256,
    vessels: bool = True,
    name: str = "ellipsoid-phantom",
) -> Case:
    """An axis-aligned ellipsoid liver with spherical tumours and exact truth.

    Parameters
    ----------
    semi_axes_mm : (3,) floats
        Semi-axes of the liver ellipsoid along world x, y, z (LPS).
    tumours : sequence of ((x, y, z), radius)
        Spherical tumours, world coordinates in mm.
    center_mm : (3,) floats
        Centre of the liver.
    spacing_mm, origin_mm, direction :
        Geometry of the labelmap grid (direction: 9 numbers, row major, orthonormal).
        ``origin_mm=None`` places the grid so it covers the liver with a 3 mm border.
    resolution : int
        Meridians of the liver mesh (tumours use a quarter, at least 32).
    vessels : bool
        Add two straight cylindrical vessels ("portal", "hepatic").

    Returns
    -------
    Case with ``truth``: ``liver_ml``, ``tumour_ml`` (list), ``tumour_centres_mm``,
    ``tumour_radii_mm``, ``semi_axes_mm``, ``center_mm``.
    """
    semi_axes = np.asarray(semi_axes_mm, dtype=np.float64)
    center = np.asarray(center_mm, dtype=np.float64)
    if semi_axes.shape != (3,) or np.any(semi_axes <= 0):
        raise InputError(f"semi_axes_mm must be three positive numbers, got {semi_axes_mm}")
    tumour_list = _tumour_list(tumours)
    liver = sphere_mesh(center, 1.0, resolution=resolution, semi_axes=semi_axes)
    tumour_meshes = [sphere_mesh(c, r, resolution=max(32, resolution // 4)) for c, r in tumour_list]
    grid = _grid(center - semi_axes, center + semi_axes, spacing_mm, origin_mm, direction, 3.0)

    def inside(points):
        return np.sum(((points - center) / semi_axes) ** 2, axis=-1) <= 1.0

    truth = _truth(4.0 / 3.0 * np.pi * np.prod(semi_axes) / 1000.0, tumour_list, semi_axes, center)
    return Case(
        name=name,
        liver=liver,
        tumours=tumour_meshes,
        vessels=_default_vessels(center, semi_axes) if vessels else {},
        liver_label=_labelmap(grid, inside, tumour_list),
        truth=truth,
    )


def _notched_radius(directions: np.ndarray, semi_axes: np.ndarray, depth: float, width: float) -> np.ndarray:
    """Radius of the liver-like surface along unit directions (..., 3).

    An ellipsoid with a groove in its upper half along the sagittal plane (x = 0), which
    splits the superior part into two lobes: star-shaped, not convex.
    """
    ellipsoid = 1.0 / np.sqrt(np.sum((directions / semi_axes) ** 2, axis=-1))
    upper = 0.5 * (1.0 + np.tanh(directions[..., 2] / 0.15))
    groove = depth * np.exp(-((directions[..., 0] / width) ** 2)) * upper
    return ellipsoid * (1.0 - groove)


def liver_like_case(
    semi_axes_mm: Sequence[float] = (100.0, 75.0, 65.0),
    *,
    notch_depth: float = 0.45,
    notch_width: float = 0.22,
    tumours=(((45.0, -10.0, 15.0), 14.0),),
    spacing_mm=(1.0, 1.0, 1.0),
    direction=None,
    resolution: int = 256,
    name: str = "liver-like-phantom",
) -> Case:
    """A non-convex liver: an ellipsoid whose superior half is split into two lobes by a
    groove in the sagittal plane (x = 0). Centre at the world origin.

    The enclosed volume is computed by Gauss-Legendre quadrature of (1/3) R^3 over the
    sphere of directions (accurate to better than 1e-6 relative), since the shape is
    star-shaped from its centre.
    """
    semi_axes = np.asarray(semi_axes_mm, dtype=np.float64)
    if not 0 <= notch_depth < 1:
        raise InputError("notch_depth must be in [0, 1)")
    tumour_list = _tumour_list(tumours)

    def radius(directions):
        return _notched_radius(directions, semi_axes, notch_depth, notch_width)

    unit = sphere_mesh((0, 0, 0), 1.0, resolution=resolution)
    directions = points_of(unit)
    liver = polydata_from_arrays(directions * radius(directions)[:, None], triangles_of(unit))
    tumour_meshes = [sphere_mesh(c, r, resolution=max(32, resolution // 4)) for c, r in tumour_list]

    nodes, weights = np.polynomial.legendre.leggauss(400)  # cos(theta)
    phi = np.linspace(0, 2 * np.pi, 1600, endpoint=False)
    cos_t, ph = np.meshgrid(nodes, phi, indexing="ij")
    sin_t = np.sqrt(1 - cos_t**2)
    dirs = np.stack([sin_t * np.cos(ph), sin_t * np.sin(ph), cos_t], axis=-1)
    volume_mm3 = float(np.sum(weights[:, None] * radius(dirs) ** 3) * (2 * np.pi / len(phi)) / 3.0)

    def inside(points):
        distance = np.linalg.norm(points, axis=-1)
        safe = points / np.maximum(distance, 1e-12)[..., None]
        safe[distance == 0] = (0.0, 0.0, 1.0)
        return distance <= radius(safe)

    grid = _grid(-semi_axes, semi_axes, spacing_mm, None, direction, 3.0)
    truth = _truth(volume_mm3 / 1000.0, tumour_list, semi_axes, np.zeros(3))
    return Case(
        name=name,
        liver=liver,
        tumours=tumour_meshes,
        vessels={},
        liver_label=_labelmap(grid, inside, tumour_list),
        truth=truth,
    )


def _quadrant_volume_mm3(semi_axes: np.ndarray, x0: float, z0: float, nodes: int = 128) -> float:
    """Volume of {x < x0, z < z0} inside the origin-centred ellipsoid of ``semi_axes``.

    Slices at fixed x are ellipses of semi-axes (b r, c r), r = sqrt(1 - x^2 / a^2); the part
    z < z0 of a slice has area b c r^2 (asin s + s sqrt(1 - s^2) + pi / 2), s = z0 / (c r)
    clipped to [-1, 1]. The area is integrated over x by Gauss-Legendre quadrature on
    pieces split where the clipping starts (|z0| = c r), so each piece is smooth.
    """
    a, b, c = semi_axes
    high = min(x0, a)
    if high <= -a:
        return 0.0
    breaks = [-a, high]
    if abs(z0) < c:
        kink = a * np.sqrt(1.0 - (z0 / c) ** 2)
        breaks += [x for x in (-kink, kink) if -a < x < high]
    breaks = np.sort(breaks)
    t, w = np.polynomial.legendre.leggauss(nodes)
    total = 0.0
    for low, up in zip(breaks[:-1], breaks[1:], strict=True):
        x = 0.5 * (up - low) * t + 0.5 * (up + low)
        r2 = np.clip(1.0 - (x / a) ** 2, 0.0, None)
        s = np.clip(z0 / (c * np.sqrt(np.maximum(r2, 1e-300))), -1.0, 1.0)
        area = b * c * r2 * (np.arcsin(s) + s * np.sqrt(1.0 - s**2) + np.pi / 2)
        total += 0.5 * (up - low) * float(np.sum(w * area))
    return total


def territory_case(
    semi_axes_mm: Sequence[float] = (90.0, 70.0, 60.0),
    tumours=(((40.0, 0.0, 30.0), 12.0),),
    *,
    split_mm: Sequence[float] = (0.0, 0.0),
    center_mm: Sequence[float] = (0.0, 0.0, 0.0),
    spacing_mm=(1.5, 1.5, 1.5),
    branch_offset_mm: float = 20.0,
    branch_step_mm: float = 2.0,
    name: str = "territory-phantom",
) -> Case:
    """An ellipsoid liver split into four vascular territories by the planes x = x0, z = z0.

    Each territory has one straight portal branch parallel to the y axis, at
    (x0 +- d, z0 +- d) in the xz plane (d = ``branch_offset_mm``), all four sampled at the
    same y values. Distances to the four sample sets then differ only by their xz part, so
    the nearest-branch classification of any point is exactly the quadrant of (x - x0,
    z - z0): the territories are the four sectors cut by the two planes.

    Parameters
    ----------
    semi_axes_mm, tumours, center_mm, spacing_mm :
        As :func:`ellipsoid_case` (axis-aligned grid). The grid is placed so that the two
        planes pass halfway between voxel centres: no voxel is on a territory boundary.
    split_mm : (x0, z0)
        Position of the planes relative to the centre (0, 0: four quarter ellipsoids).
    branch_offset_mm, branch_step_mm :
        Distance of each branch from both planes, and the spacing of its points.

    Returns
    -------
    Case whose ``truth`` adds ``territory_names`` (right/left = x < x0 / x > x0 in LPS,
    inferior/superior = z < z0 / z > z0), ``territory_ml`` (name -> exact volume: a
    quarter ellipsoid when the planes pass through the centre, else Gauss-Legendre
    quadrature), ``branches_mm`` (name -> (n, 3) points), ``split_mm`` (world x0, z0) and
    ``tumour_territories`` (names of the sectors each tumour sphere reaches). Its vessels
    are one cylinder per branch, ``"portal <name>"``.
    """
    semi_axes = np.asarray(semi_axes_mm, dtype=np.float64)
    center = np.asarray(center_mm, dtype=np.float64)
    if semi_axes.shape != (3,) or np.any(semi_axes <= 0):
        raise InputError(f"semi_axes_mm must be three positive numbers, got {semi_axes_mm}")
    x0, z0 = (float(v) for v in split_mm)
    if not (abs(x0) < semi_axes[0] and abs(z0) < semi_axes[2]):
        raise InputError("split_mm must place both planes inside the liver (|x0| < a, |z0| < c)")
    if branch_offset_mm <= 0 or branch_step_mm <= 0:
        raise InputError("branch_offset_mm and branch_step_mm must be positive")
    tumour_list = _tumour_list(tumours)
    spacing = np.broadcast_to(np.asarray(spacing_mm, dtype=np.float64), (3,)).copy()
    if np.any(spacing <= 0):
        raise InputError(f"spacing_mm must be positive, got {tuple(spacing)}")
    # Grid origin half a voxel off the planes (the y axis has no plane: use the centre).
    planes = center + np.array([x0, 0.0, z0])
    low = center - semi_axes - 3.0
    origin = planes - (np.ceil((planes - low) / spacing) + 0.5) * spacing
    grid = _grid(center - semi_axes, center + semi_axes, spacing, origin, None, 3.0)

    def inside(points):
        return np.sum(((points - center) / semi_axes) ** 2, axis=-1) <= 1.0

    names = ("right-inferior", "right-superior", "left-inferior", "left-superior")
    signs = ((-1, -1), (-1, 1), (1, -1), (1, 1))
    y = np.arange(-0.6 * semi_axes[1], 0.6 * semi_axes[1] + 1e-9, branch_step_mm) + center[1]
    branches = {}
    for key, (sx, sz) in zip(names, signs, strict=True):
        xz = planes[[0, 2]] + branch_offset_mm * np.array([sx, sz])
        branches[key] = np.column_stack([np.full(len(y), xz[0]), y, np.full(len(y), xz[1])])
    whole = 4.0 / 3.0 * np.pi * float(np.prod(semi_axes))
    low_low = _quadrant_volume_mm3(semi_axes, x0, z0)
    low_x = _quadrant_volume_mm3(semi_axes, x0, np.inf)
    low_z = _quadrant_volume_mm3(semi_axes, np.inf, z0)
    volumes = (low_low, low_x - low_low, low_z - low_low, whole - low_x - low_z + low_low)
    reached = []
    for centre, radius in tumour_list:
        offset = (centre - planes)[[0, 2]]
        # Distance from the sphere's centre to each quadrant of the xz plane.
        gaps = [np.hypot(*np.maximum(0.0, -np.array(sign) * offset)) for sign in signs]
        reached.append([n for n, gap in zip(names, gaps, strict=True) if gap < radius])
    truth = _truth(whole / 1000.0, tumour_list, semi_axes, center) | {
        "territory_names": names,
        "territory_ml": {n: float(v) / 1000.0 for n, v in zip(names, volumes, strict=True)},
        "branches_mm": branches,
        "split_mm": (float(planes[0]), float(planes[2])),
        "tumour_territories": reached,
    }
    vessels = {f"portal {n}": cylinder_mesh(line[0], line[-1], 2.0) for n, line in branches.items()}
    return Case(
        name=name,
        liver=sphere_mesh(center, 1.0, resolution=256, semi_axes=semi_axes),
        tumours=[sphere_mesh(c, r, resolution=64) for c, r in tumour_list],
        vessels=vessels,
        liver_label=_labelmap(grid, inside, tumour_list),
        truth=truth,
    )
