"""Checks of hostile inputs: mesh files, mesh orientation and overlap, image geometry, sizes.

Every check here either repairs an input whose fix is unambiguous (and says so in a
warning the plan keeps) or raises :class:`InputError` saying what to change. None of
them lets a wrong input through as a number (issue "nothing silently wrong"):

- mesh files are checked against their own size before a reader allocates what they
  declare, and every cell index is checked after reading, before any VTK filter runs
  (an index past the points crashes the filters);
- closed meshes get one consistent, outward orientation (per connected region, by the
  sign of its enclosed volume, divergence theorem); a mesh that cannot be oriented
  (non-orientable, or a reversed region inside another) is refused;
- the liver must not overlap itself: the volume its triangles enclose (which counts an
  overlap twice) must equal the volume of the points inside it by the crossing parity
  (which counts it zero times);
- tumours and vessels must lie in the liver; image directions must be orthonormal;
- every size parameter is bounded by an estimate of the memory it needs.
"""

from __future__ import annotations

import logging
import os
import re
from pathlib import Path

import numpy as np
import SimpleITK as sitk
from vtkmodules.util import numpy_support
from vtkmodules.vtkCommonCore import reference
from vtkmodules.vtkCommonDataModel import vtkPolyData, vtkStaticCellLocator
from vtkmodules.vtkFiltersCore import vtkPolyDataNormals
from vtkmodules.vtkFiltersModeling import vtkSelectEnclosedPoints

from ..errors import InputError

__all__ = [
    "MEMORY_BUDGET_BYTES",
    "check_mesh_file",
    "check_cell_indices",
    "orient_outward",
    "self_overlap_mm3",
    "inside_fraction",
    "check_direction",
    "check_image_size",
    "check_memory",
    "check_plan_sizes",
    "check_coordinates",
    "MAX_COORDINATE_MM",
]

log = logging.getLogger(__name__)

#: Largest coordinate accepted anywhere (mm): 100 m is past any patient and far below
#: the range where squared distances overflow.
MAX_COORDINATE_MM = 1e5


def _physical_memory_bytes() -> int:
    try:
        return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        return 8 << 30


#: What one computation may use: half the machine's memory, at most 16 GiB.
MEMORY_BUDGET_BYTES = min(_physical_memory_bytes() // 2, 16 << 30)


# ---------------------------------------------------------------- mesh files, before reading

_LEGACY_COUNT = re.compile(
    rb"^[ \t]*(POINTS|VERTICES|LINES|POLYGONS|TRIANGLE_STRIPS|POINT_DATA|CELL_DATA)[ \t]+(\d+)(?:[ \t]+(\d+))?",
    re.MULTILINE,
)
_XML_COUNT = re.compile(rb'Number(?:Of)?(Points|Verts|Lines|Strips|Polys)="\s*(\d+)\s*"')
_PLY_ELEMENT = re.compile(r"^element\s+(\S+)\s+(\d+)\s*$")
_PLY_SIZES = {"char": 1, "uchar": 1, "int8": 1, "uint8": 1, "short": 2, "ushort": 2, "int16": 2, "uint16": 2,
              "int": 4, "uint": 4, "int32": 4, "uint32": 4, "float": 4, "float32": 4, "double": 8, "float64": 8}
#: zlib cannot compress better than about 1032:1.
_ZLIB_RATIO = 1100


def check_mesh_file(path: Path, suffix: str) -> None:
    """Refuse a mesh file that declares more data than it can hold.

    Each declared value takes at least one byte of the file (ASCII or binary), or one
    1100th of a byte in a compressed .vtp, so a reader never allocates more than a small
    multiple of the file's size.

    Raises
    ------
    InputError
        Naming the file, the declared count and the file's size.
    """
    size = path.stat().st_size
    if suffix == ".vtk":
        with open(path, "rb") as handle:
            data = handle.read()
        for keyword, first, second in _LEGACY_COUNT.findall(data):
            values = int(first) * (3 if keyword == b"POINTS" else 1)
            if second and keyword not in (b"POINTS",):
                values = max(values, int(second))
            _declared(path, keyword.decode(), values, size)
        _check_legacy_cells(data, path)
    elif suffix == ".vtp":
        with open(path, "rb") as handle:
            head = handle.read(1 << 16)
        ratio = _ZLIB_RATIO if b"compressor" in head else 1
        for kind, count in _XML_COUNT.findall(head):
            _declared(path, f"NumberOf{kind.decode()}", int(count) * (3 if kind == b"Points" else 1), size * ratio)
    elif suffix == ".ply":
        _check_ply_header(path, size)
    elif suffix == ".stl":
        with open(path, "rb") as handle:
            head = handle.read(84)
        if len(head) == 84 and not head[:5].lower() == b"solid":
            triangles = int(np.frombuffer(head[80:84], "<u4")[0])
            _declared(path, "binary STL triangle count", 84 + 50 * triangles, size)


_LEGACY_CELLS = re.compile(rb"^[ \t]*(VERTICES|LINES|POLYGONS|TRIANGLE_STRIPS)[ \t]+(\d+)[ \t]+(\d+)[^\n]*\n", re.MULTILINE)


def _check_legacy_cells(data: bytes, path: Path) -> None:
    """Walk the cell lists of a legacy .vtk file: each cell's vertex count must fit in the
    list (the VTK reader trusts it and crashes on a cell of 1e9 vertices in a list of 4)."""
    binary = b"\nBINARY" in data[:256].upper()
    for match in _LEGACY_CELLS.finditer(data):
        keyword, cells, size = match.group(1).decode(), int(match.group(2)), int(match.group(3))
        start = match.end()
        if data[start:start + 7] == b"OFFSETS":
            continue  # VTK 5 layout: offsets and connectivity, whose indices are checked after reading
        if binary:
            values = np.frombuffer(data, dtype=">i4", count=size, offset=start) if start + 4 * size <= len(data) else None
        else:
            tokens = data[start:].split(maxsplit=size)[:size]
            try:
                values = np.array(tokens, dtype=np.int64) if len(tokens) == size else None
            except ValueError:
                values = None
        if values is None:
            raise InputError(f"{path}: the {keyword} list is shorter than the {size} values it declares: the file is truncated")
        if size == 4 * cells and np.all(values[::4] == 3):
            continue  # all triangles
        position, count = 0, 0
        while position < size:
            length = int(values[position])
            if length < 0 or position + 1 + length > size:
                raise InputError(
                    f"{path}: a {keyword} cell declares {length} vertices but its list holds only {size} values: "
                    "the file is corrupt; export the mesh again"
                )
            position += 1 + length
            count += 1
        if count != cells:
            raise InputError(f"{path}: the {keyword} list holds {count} cells, not the {cells} it declares: the file is corrupt")


def _declared(path: Path, what: str, values: int, capacity: int) -> None:
    if values > capacity:
        raise InputError(
            f"{path}: its {what} need at least {values} bytes but the file has only {capacity}: "
            "the file is corrupt or truncated; export the mesh again"
        )


def _check_ply_header(path: Path, size: int) -> None:
    with open(path, "rb") as handle:
        head = handle.read(1 << 16)
    end = head.find(b"end_header")
    if not head.startswith(b"ply") or end < 0:
        raise InputError(f"{path}: not a PLY file (no 'ply' ... 'end_header' header)")
    lines = head[:end].decode("ascii", errors="replace").splitlines()
    ascii_format = any(line.startswith("format ascii") for line in lines)
    needed, count = 0, 0
    for line in lines:
        match = _PLY_ELEMENT.match(line.strip())
        if match:
            count = int(match.group(2))
            continue
        words = line.split()
        if words[:1] == ["property"] and len(words) >= 3:
            # A list takes at least its count; a scalar its size (ASCII: a digit and a space).
            width = _PLY_SIZES.get(words[2] if words[1] == "list" else words[1], 1)
            needed += count * (2 if ascii_format else width)
    _declared(path, "PLY elements", needed, size)


def check_cell_indices(polydata: vtkPolyData, path) -> None:
    """Refuse cells that refer to points the mesh does not have (before any filter runs)."""
    n_points = polydata.GetNumberOfPoints()
    for kind, cells in (("polygon", polydata.GetPolys()), ("line", polydata.GetLines()),
                        ("vertex", polydata.GetVerts()), ("strip", polydata.GetStrips())):
        if cells is None or cells.GetNumberOfCells() == 0:
            continue
        connectivity = numpy_support.vtk_to_numpy(cells.GetConnectivityArray())
        offsets = numpy_support.vtk_to_numpy(cells.GetOffsetsArray())
        if len(offsets) and (offsets[0] != 0 or offsets[-1] != len(connectivity) or np.any(np.diff(offsets) < 0)):
            raise InputError(f"{path}: the {kind} cells are inconsistent (their sizes do not add up): the file is corrupt")
        if len(connectivity) and (connectivity.min() < 0 or connectivity.max() >= n_points):
            raise InputError(
                f"{path}: a {kind} refers to point {int(connectivity.max())} but the mesh has {n_points} points: "
                "the file is corrupt; export the mesh again"
            )


# ---------------------------------------------------------------- orientation and overlap

def _signed_volumes(points: np.ndarray, triangles: np.ndarray, region: np.ndarray, n_regions: int) -> np.ndarray:
    centred = points - points.mean(axis=0)
    a, b, c = (centred[triangles[:, k]] for k in range(3))
    tetra = np.einsum("ij,ij->i", a, np.cross(b, c)) / 6.0
    return np.bincount(region, weights=tetra, minlength=n_regions)


def _edge_directions(triangles: np.ndarray, n_points: int) -> tuple[int, int, int]:
    """(edges used twice in the same direction, boundary edges, non-manifold edges)."""
    directed = triangles[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    low, high = directed.min(axis=1), directed.max(axis=1)
    key = low * np.int64(n_points) + high
    forward = directed[:, 0] < directed[:, 1]
    order = np.argsort(key, kind="stable")
    key, forward = key[order], forward[order]
    unique, start, counts = np.unique(key, return_index=True, return_counts=True)
    forward_count = np.add.reduceat(forward.astype(np.int64), start)
    pairs = counts == 2
    same = int(np.sum(pairs & (forward_count != 1)))
    return same, int(np.sum(counts == 1)), int(np.sum(counts > 2))


def _regions(triangles: np.ndarray, n_points: int) -> tuple[np.ndarray, int]:
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    edges = triangles[:, [0, 1, 1, 2]].reshape(-1, 2)
    graph = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n_points, n_points))
    n_regions, label = connected_components(graph, directed=False)
    region = label[triangles[:, 0]]
    used, region = np.unique(region, return_inverse=True)
    return region.astype(np.int64), len(used)


def _consistent(mesh: vtkPolyData) -> vtkPolyData:
    normals = vtkPolyDataNormals()
    normals.SetInputData(mesh)
    normals.ConsistencyOn()
    normals.AutoOrientNormalsOff()
    normals.SplittingOff()
    normals.NonManifoldTraversalOff()
    # With no normals to compute the filter skips its consistency pass.
    normals.ComputePointNormalsOn()
    normals.ComputeCellNormalsOff()
    normals.Update()
    output = vtkPolyData()
    output.ShallowCopy(normals.GetOutput())
    return output


def orient_outward(mesh: vtkPolyData, name: str) -> tuple[vtkPolyData, list[str]]:
    """One consistent orientation with outward normals, or a refusal.

    Parameters
    ----------
    mesh : vtkPolyData of triangles
    name : str
        How the warning and error messages call the mesh (e.g. its file).

    Returns
    -------
    (mesh, warnings): the input itself when it is already oriented outward, else a
    repaired copy and a warning saying what was changed.

    Raises
    ------
    InputError
        The mesh cannot be oriented (a Moebius-like region, or a reversed region inside
        another one, which could be a cavity or an inverted copy).
    """
    from .geometry import points_of, polydata_from_arrays, triangles_of

    points, triangles = points_of(mesh), triangles_of(mesh)
    if len(triangles) == 0:
        return mesh, []
    original = triangles
    same, _, _ = _edge_directions(triangles, len(points))
    region, n_regions = _regions(triangles, len(points))
    volumes = _signed_volumes(points, triangles, region, n_regions)
    if same == 0 and np.all(volumes >= 0):
        return mesh, []
    if same:
        repaired = _consistent(mesh)
        points, triangles = points_of(repaired), triangles_of(repaired)
        still, _, _ = _edge_directions(triangles, len(points))
        if still or len(triangles) != len(original):
            raise InputError(
                f"{name}: the triangles cannot be given one orientation ({same} edges join triangles of opposite "
                "orientation and no consistent choice exists: a non-orientable or self-touching surface); "
                "repair the mesh (e.g. remesh the segmentation)"
            )
        region, n_regions = _regions(triangles, len(points))
        volumes = _signed_volumes(points, triangles, region, n_regions)
    reversed_regions = np.flatnonzero(volumes < 0)
    if len(reversed_regions):
        if n_regions > 1:
            _refuse_nested(points, triangles, region, reversed_regions, name)
        flip = np.isin(region, reversed_regions)
        triangles = triangles.copy()
        triangles[flip] = triangles[flip][:, [0, 2, 1]]
    # The filters keep the points and the order of the triangles: compare their normals,
    # and reverse exactly those of the input (the vertex order of the rest is kept).
    if not np.array_equal(np.sort(original, axis=1), np.sort(triangles, axis=1)):
        raise InputError(f"{name}: the orientation repair changed the triangles; repair the mesh")
    reverse = np.einsum("ij,ij->i", _normals(points, original), _normals(points, triangles)) < 0
    triangles = original.copy()
    triangles[reverse] = original[reverse][:, [0, 2, 1]]
    flipped = int(np.count_nonzero(reverse))
    warning = (f"{name}: {flipped} of {len(triangles)} triangles ({100.0 * flipped / len(triangles):.0f} %) faced "
               "inward; they were reversed so the whole surface faces outward")
    log.info(warning)
    return polydata_from_arrays(points, triangles), [warning]


def _normals(points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    a, b, c = (points[triangles[:, k]] for k in range(3))
    return np.cross(b - a, c - a)


def _refuse_nested(points, triangles, region, reversed_regions, name) -> None:
    """A reversed region inside another one is a cavity or an inverted copy: ambiguous."""
    from .geometry import polydata_from_arrays

    for index in reversed_regions:
        probe = points[triangles[region == index][0, 0]][None, :]
        others = triangles[region != index]
        if inside_fraction(polydata_from_arrays(points, others), probe) > 0:
            raise InputError(
                f"{name}: a region of the surface faces inward and lies inside another region (a cavity or an "
                "inverted copy): the orientation is ambiguous; remove the inner region or fix its orientation"
            )


def inside_fraction(surface: vtkPolyData, points: np.ndarray, *, tolerance_mm: float = 0.0) -> float:
    """Fraction of ``points`` (n, 3) inside a closed surface (vtkSelectEnclosedPoints), or
    outside it by at most ``tolerance_mm`` (segmentations of neighbouring structures
    disagree by about a voxel)."""
    points = np.asarray(points, dtype=np.float64)
    if len(points) == 0:
        return 0.0
    inside = _inside(surface, points)
    if tolerance_mm > 0 and not np.all(inside):
        locator = vtkStaticCellLocator()
        locator.SetDataSet(surface)
        locator.BuildLocator()
        closest, cell, sub, distance2 = [0.0, 0.0, 0.0], reference(0), reference(0), reference(0.0)
        for index in np.flatnonzero(~inside):
            locator.FindClosestPoint(points[index], closest, cell, sub, distance2)
            inside[index] = distance2.get() <= tolerance_mm**2
    return float(np.mean(inside))


def _inside(surface: vtkPolyData, points: np.ndarray) -> np.ndarray:
    from .geometry import polydata_from_arrays

    query = polydata_from_arrays(points)
    select = vtkSelectEnclosedPoints()
    select.SetInputData(query)
    select.SetSurfaceData(surface)
    select.CheckSurfaceOff()
    select.Update()
    inside = numpy_support.vtk_to_numpy(select.GetOutput().GetPointData().GetArray("SelectedPoints"))
    return inside > 0


def self_overlap_mm3(mesh: vtkPolyData, *, voxels: int = 400_000) -> tuple[float, float]:
    """Volume a closed, outward mesh encloses more than once, and the voxel size used.

    The divergence-theorem volume integrates the winding number (an overlap counts
    twice); the voxelised volume of the crossing parity counts an overlap zero times.
    Their difference is twice the overlap, up to the voxelisation error.

    Returns
    -------
    (overlap_mm3, voxel_mm): half the difference, and the voxel edge it was measured at.
    """
    from .geometry import enclosed_volume_mm3, grid_around, label_from_surface, points_of

    points = points_of(mesh)
    extent = np.ptp(points, axis=0) + 4.0
    spacing = float(np.cbrt(np.prod(extent) / voxels))
    reference = grid_around(points, spacing, margin_mm=2.0 * spacing)
    label = label_from_surface(mesh, reference, value=1)
    parity_mm3 = float(np.count_nonzero(sitk.GetArrayViewFromImage(label))) * spacing**3
    return max(0.0, (enclosed_volume_mm3(mesh) - parity_mm3) / 2.0), spacing


# ---------------------------------------------------------------- images, coordinates, sizes

def check_direction(image: sitk.Image, path) -> None:
    """Refuse a non-orthonormal image direction or a non-positive spacing."""
    direction = np.array(image.GetDirection(), dtype=np.float64).reshape(3, 3)
    if not np.allclose(direction.T @ direction, np.eye(3), atol=1e-4):
        raise InputError(
            f"{path}: the image direction {np.round(direction, 4).tolist()} is not orthonormal (its axes are "
            "skewed or scaled), so its voxel volumes are undefined; resample the image onto an orthonormal grid"
        )
    spacing = np.asarray(image.GetSpacing(), dtype=np.float64)
    if not (np.all(np.isfinite(spacing)) and np.all(spacing > 0)):
        raise InputError(f"{path}: the image spacing {tuple(spacing)} must be positive and finite")
    origin = np.asarray(image.GetOrigin(), dtype=np.float64)
    check_coordinates(origin[None, :], f"{path}: image origin")


def check_coordinates(points, name: str) -> None:
    """Refuse coordinates beyond :data:`MAX_COORDINATE_MM` (they overflow distances)."""
    points = np.asarray(points, dtype=np.float64)
    if points.size and not np.all(np.abs(points) <= MAX_COORDINATE_MM):
        raise InputError(
            f"{name}: coordinates up to {np.nanmax(np.abs(points)):.3g} mm, beyond the {MAX_COORDINATE_MM:g} mm "
            "accepted: check the units and the frame of the file"
        )


def check_memory(nbytes: float, what: str, change: str) -> None:
    """Refuse a computation whose estimated memory exceeds :data:`MEMORY_BUDGET_BYTES`."""
    if not nbytes <= MEMORY_BUDGET_BYTES:
        raise InputError(
            f"{what} would need about {nbytes / 2**30:.3g} GiB of memory (at most {MEMORY_BUDGET_BYTES / 2**30:.3g} GiB "
            f"is available): {change}"
        )


#: Generous estimates of the bytes each unit costs across the stages that use it: a filled
#: grid point (Coons filling and the least-squares surface fit), a surface mesh sample
#: (mesh, skirt, distances, clip) and a contour point (EFA fit and resampling).
BYTES_PER_GRID_POINT = 4096
BYTES_PER_MESH_SAMPLE = 2048
BYTES_PER_CONTOUR_POINT = 4096
#: A voxel of the volumetry (label, barrier, region growth, masks, distances).
BYTES_PER_VOXEL = 48


def check_plan_sizes(*, grid=None, mesh_resolution=None, contour_points=None, n_control=None) -> None:
    """Bound the size parameters of a plan by their memory estimate (each names its option)."""
    if grid is not None and n_control is not None:
        # The least-squares fit's dense matrix: one row per grid point, one column per control point.
        check_memory(float(np.prod(grid, dtype=np.float64)) * float(np.prod(n_control, dtype=np.float64)) * 8 * 4,
                     f"fitting {n_control[0]} x {n_control[1]} control points", "choose a smaller --n-control or --grid")
    if grid is not None:
        check_memory(float(np.prod(grid, dtype=np.float64)) * BYTES_PER_GRID_POINT, f"a {grid[0]} x {grid[1]} grid",
                     "choose a smaller --grid (the default is 50,50)")
    if mesh_resolution is not None:
        check_memory(float(np.prod(mesh_resolution, dtype=np.float64)) * BYTES_PER_MESH_SAMPLE,
                     f"a {mesh_resolution[0]} x {mesh_resolution[1]} surface mesh",
                     "choose a smaller --resolution (the default is 200,200)")
    if contour_points is not None:
        check_memory(float(contour_points) * BYTES_PER_CONTOUR_POINT, f"{contour_points} contour points",
                     "choose fewer --contour-points (the default is 100)")


def check_image_size(path) -> None:
    """Refuse an image whose header declares more voxels than memory holds (before reading)."""
    reader = sitk.ImageFileReader()
    reader.SetFileName(str(path))
    reader.ReadImageInformation()
    size = np.asarray(reader.GetSize(), dtype=np.float64)
    # 8 bytes a component: the widest pixel type, and the label arrays made from it.
    check_memory(float(np.prod(size)) * 8 * reader.GetNumberOfComponents(),
                 f"{path}: the image of {' x '.join(str(int(s)) for s in size)} voxels", "crop or resample it")
