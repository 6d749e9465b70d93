"""Reading and writing meshes and images (patient folders: :func:`liverplan.cases.layouts.read_case`).

Meshes: .vtk (legacy), .vtp, .stl, .ply, .obj. Images: anything SimpleITK reads
(.nrrd, .nii, .nii.gz, .mha, .seg.nrrd). Every write is atomic (a temporary file in the
same folder, then a rename), so an interrupted run never leaves a half-written file.
Every unusable input raises :class:`liverplan.InputError` naming the file and the problem.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import re
import tempfile
import threading
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import SimpleITK as sitk
from vtkmodules.vtkCommonCore import vtkObject, vtkOutputWindow
from vtkmodules.vtkCommonDataModel import vtkPolyData
from vtkmodules.vtkCommonMisc import vtkErrorCode
from vtkmodules.vtkIOGeometry import vtkOBJReader, vtkOBJWriter, vtkSTLReader, vtkSTLWriter
from vtkmodules.vtkIOLegacy import vtkPolyDataReader, vtkPolyDataWriter
from vtkmodules.vtkIOPLY import vtkPLYReader, vtkPLYWriter
from vtkmodules.vtkIOXML import vtkXMLPolyDataReader, vtkXMLPolyDataWriter

from ..errors import InputError
from ..kernels.geometry import clean_triangulate, points_of
from ..kernels.validation import (
    check_cell_indices,
    check_coordinates,
    check_direction,
    check_image_size,
    check_mesh_file,
)
from .case import FIRST_TUMOUR_VALUE, LIVER_VALUE, Case

__all__ = [
    "MESH_SUFFIXES",
    "IMAGE_SUFFIXES",
    "read_mesh",
    "write_mesh",
    "read_image",
    "write_image",
    "atomic_path",
    "write_text",
    "sha256_of",
    "segment_names",
    "read_markups",
    "case_info",
]

MESH_SUFFIXES = (".vtk", ".vtp", ".stl", ".ply", ".obj")
IMAGE_SUFFIXES = (".seg.nrrd", ".nrrd", ".nhdr", ".nii.gz", ".nii", ".mha", ".mhd")

_MESH_READERS = {
    ".vtk": vtkPolyDataReader,
    ".vtp": vtkXMLPolyDataReader,
    ".stl": vtkSTLReader,
    ".ply": vtkPLYReader,
    ".obj": vtkOBJReader,
}


def _vtk_name(path) -> str | bytes:
    """The file name as VTK takes it: bytes when it is not UTF-8 (VTK encodes str as UTF-8)."""
    name = str(path)
    try:
        name.encode("utf-8")
    except UnicodeEncodeError:
        return os.fsencode(name)
    return name


@contextlib.contextmanager
def _sitk_name(path) -> Iterator[str]:
    """A name SimpleITK can open for ``path``: itself, or an ASCII symbolic link to it when
    the name is not UTF-8 (SimpleITK aborts the process on such a name)."""
    name = str(path)
    try:
        name.encode("utf-8")
    except UnicodeEncodeError:
        with tempfile.TemporaryDirectory(prefix="liverplan-") as folder:
            alias = os.path.join(folder, "file" + _suffix(Path(path), IMAGE_SUFFIXES))
            os.symlink(os.path.abspath(name), alias)
            yield alias
        return
    yield name


def _suffix(path: Path, known: tuple[str, ...]) -> str:
    name = path.name.lower()
    for suffix in known:
        if name.endswith(suffix):
            return suffix
    return path.suffix.lower()


class _VtkErrorCatcher:
    """Collects VTK error messages (VTK reports read failures there, not as exceptions)."""

    def __init__(self) -> None:
        self.messages: list[str] = []

    def __call__(self, caller, event) -> None:  # vtk observer signature
        self.messages.append(str(event))

    @contextlib.contextmanager
    def watching(self, algorithm) -> Iterator[None]:
        tags = [algorithm.AddObserver("ErrorEvent", self), algorithm.AddObserver("WarningEvent", self)]
        output_window = vtkOutputWindow.GetInstance()
        previous = vtkObject.GetGlobalWarningDisplay()
        vtkObject.GlobalWarningDisplayOff()
        try:
            yield
        finally:
            vtkObject.SetGlobalWarningDisplay(previous)
            for tag in tags:
                algorithm.RemoveObserver(tag)
            del output_window


def read_mesh(path, *, min_triangles: int = 1) -> vtkPolyData:
    """Read a triangle mesh (.vtk, .vtp, .stl, .ply, .obj) and check it.

    Polygons are triangulated and duplicate points merged. The file's coordinates are taken
    as they are (mesh files carry no frame: see DESIGN.md).

    Raises
    ------
    InputError
        Missing, unreadable, empty, non-triangle (after triangulation: no polygons) or
        non-finite meshes, naming the file.
    """
    path = Path(path)
    suffix = _suffix(path, MESH_SUFFIXES)
    if suffix not in _MESH_READERS:
        raise InputError(f"{path}: unknown mesh format {suffix!r}; use one of {', '.join(MESH_SUFFIXES)}")
    if not path.is_file():
        raise InputError(f"{path}: file not found")
    if path.stat().st_size == 0:
        raise InputError(f"{path}: the file is empty")
    if suffix == ".vtk" and not _looks_like_legacy_polydata(path):
        raise InputError(f"{path}: not a legacy VTK polydata file (no 'DATASET POLYDATA' header)")
    check_mesh_file(path, suffix)
    reader = _MESH_READERS[suffix]()
    reader.SetFileName(_vtk_name(path))
    catcher = _VtkErrorCatcher()
    with catcher.watching(reader):
        reader.Update()
    polydata = reader.GetOutput()
    if catcher.messages and (polydata is None or polydata.GetNumberOfPoints() == 0):
        raise InputError(f"{path}: could not be read as a mesh (truncated or corrupt file)")
    if polydata is None or polydata.GetNumberOfPoints() == 0:
        raise InputError(f"{path}: the mesh has no points")
    check_cell_indices(polydata, path)
    points = points_of(polydata)
    if not np.all(np.isfinite(points)):
        raise InputError(f"{path}: the mesh has NaN or infinite point coordinates")
    check_coordinates(points, str(path))
    mesh = clean_triangulate(polydata)
    if mesh.GetNumberOfPolys() < min_triangles:
        raise InputError(f"{path}: the file holds no triangles (points or lines only): a surface mesh is needed")
    if catcher.messages:
        raise InputError(f"{path}: the reader reported an error ({catcher.messages[0]}); the file may be truncated")
    return mesh


def _looks_like_legacy_polydata(path: Path) -> bool:
    with open(path, "rb") as handle:
        head = handle.read(1024)
    if not head.startswith(b"# vtk DataFile"):
        return False
    return b"POLYDATA" in head.upper()


_UMASK_LOCK = threading.Lock()


@contextlib.contextmanager
def atomic_path(path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` on success.

    The temporary name keeps the file's suffixes so format-by-extension writers work.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    suffix = "".join(path.suffixes) or ".tmp"
    handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name.split('.')[0]}-", suffix=suffix)
    os.close(handle)
    temporary_path = Path(temporary)
    try:
        yield temporary_path
        # mkstemp creates owner-only files; outputs get the usual permissions instead.
        # The umask can only be read by setting it: one thread at a time (outputs are
        # written from two).
        with _UMASK_LOCK:
            umask = os.umask(0)
            os.umask(umask)
        os.chmod(temporary_path, 0o666 & ~umask)
        os.replace(temporary_path, path)
    finally:
        if temporary_path.exists():
            temporary_path.unlink()


def write_text(path, text: str) -> Path:
    """Write a text file atomically (UTF-8)."""
    with atomic_path(path) as temporary:
        temporary.write_text(text, encoding="utf-8")
    return Path(path)


def write_mesh(polydata: vtkPolyData, path) -> Path:
    """Write a mesh atomically; the format follows the suffix (.vtk, .vtp, .stl, .ply, .obj)."""
    path = Path(path)
    suffix = _suffix(path, MESH_SUFFIXES)
    writers = {
        ".vtk": vtkPolyDataWriter,
        ".vtp": vtkXMLPolyDataWriter,
        ".stl": vtkSTLWriter,
        ".ply": vtkPLYWriter,
        ".obj": vtkOBJWriter,
    }
    if suffix not in writers:
        raise InputError(f"{path}: unknown mesh format {suffix!r}; use one of {', '.join(MESH_SUFFIXES)}")
    with atomic_path(path) as temporary:
        writer = writers[suffix]()
        writer.SetFileName(_vtk_name(temporary))
        writer.SetInputData(polydata)
        if suffix == ".vtk":
            writer.SetFileVersion(42)  # readable by Slicer and older VTK
        if suffix == ".vtp":
            # zlib at its fastest level: the float arrays compress no better at VTK's default
            # level 5 (3.30 against 3.30 MB for a plan's surface), in a third of the time.
            writer.SetCompressionLevel(1)
        catcher = _VtkErrorCatcher()
        with catcher.watching(writer):
            status = writer.Write()
        if status != 1 or writer.GetErrorCode() != 0 or catcher.messages:
            code = vtkErrorCode.GetStringFromErrorCode(writer.GetErrorCode())
            raise InputError(f"{path}: could not write the mesh ({code}): free disk space or choose another --out")
    return path


def read_image(path) -> sitk.Image:
    """Read an image with SimpleITK (its physical space: LPS, mm)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: file not found")
    if path.stat().st_size == 0:
        raise InputError(f"{path}: the file is empty")
    try:
        with _sitk_name(path) as name:
            check_image_size(name)
            image = sitk.ReadImage(name)
    except RuntimeError as exc:
        first_line = str(exc).strip().splitlines()[-1] if str(exc).strip() else "unknown error"
        raise InputError(f"{path}: could not be read as an image ({first_line})") from None
    if image.GetDimension() != 3:
        raise InputError(f"{path}: a 3D image is needed, this one has {image.GetDimension()} dimensions")
    check_direction(image, path)
    return image


def write_image(image: sitk.Image, path, *, compress: bool = True) -> Path:
    """Write an image atomically; the format follows the suffix."""
    path = Path(path)
    with atomic_path(path) as temporary:
        try:
            with _sitk_name(temporary) as name:
                sitk.WriteImage(image, name, useCompression=compress)
        except RuntimeError as exc:
            reason = str(exc).strip().splitlines()[-1] if str(exc).strip() else "unknown error"
            raise InputError(f"{path}: could not write the image ({reason}): free disk space or choose another --out") from None
    return path


def sha256_of(path) -> str:
    """SHA-256 of a file's bytes (the plan's record of its inputs); of a folder (a DICOM
    series), of its files' names and bytes in name order."""
    digest = hashlib.sha256()
    path = Path(path)
    for member in sorted(p for p in path.iterdir() if p.is_file()) if path.is_dir() else [path]:
        if path.is_dir():
            digest.update(member.name.encode("utf-8", "surrogateescape"))
        with open(member, "rb") as handle:
            for block in iter(lambda h=handle: h.read(1 << 20), b""):
                digest.update(block)
    return digest.hexdigest()


def segment_names(image: sitk.Image) -> dict[str, int]:
    """Segment name -> label value of a Slicer .seg.nrrd (its ``SegmentN_*`` metadata).

    Only segments of layer 0 are returned (overlapping segments on other layers are not
    supported: export the segmentation as one labelmap in Slicer instead).
    """
    names: dict[str, int] = {}
    for key in image.GetMetaDataKeys():
        match = re.fullmatch(r"Segment(\d+)_Name", key)
        if not match:
            continue
        index = match.group(1)
        layer_key, value_key = f"Segment{index}_Layer", f"Segment{index}_LabelValue"
        if image.HasMetaDataKey(layer_key) and image.GetMetaData(layer_key).strip() not in ("", "0"):
            raise InputError("the .seg.nrrd has overlapping segments (several layers): export it as a labelmap")
        value = int(image.GetMetaData(value_key)) if image.HasMetaDataKey(value_key) else int(index) + 1
        names[image.GetMetaData(key)] = value
    return names


def read_markups(path) -> np.ndarray:
    """Control points of a Slicer markups file (.mrk.json) or a text file of ``X Y Z`` rows.

    Markups in RAS (Slicer's scene frame, ``"coordinateSystem": "RAS"``) are converted to
    LPS; LPS markups (what Slicer writes to files by default) are taken as they are.

    Returns
    -------
    (n, 3) float64 array in LPS millimetres.
    """
    import json

    from ..kernels.geometry import as_points, ras_to_lps

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: file not found")
    text = path.read_text(encoding="utf-8", errors="replace")
    if path.name.lower().endswith(".json"):
        try:
            document = json.loads(text)
            markup = document["markups"][0]
            points = [p["position"] for p in markup["controlPoints"]]
        except (json.JSONDecodeError, KeyError, IndexError, TypeError, RecursionError) as exc:
            raise InputError(f"{path}: not a Slicer markups file ({type(exc).__name__}: {exc})") from None
        system = str(markup.get("coordinateSystem", "LPS")).upper()
        if system not in ("LPS", "RAS"):
            raise InputError(f"{path}: unknown coordinateSystem {system!r}")
        array = as_points(points, f"{path}: control points")
        check_coordinates(array, f"{path}: control points")
        return ras_to_lps(array) if system == "RAS" else array
    try:
        array = np.loadtxt(path, delimiter=None if "," not in text else ",", ndmin=2)
    except ValueError as exc:
        raise InputError(f"{path}: expected rows of X Y Z numbers ({exc})") from None
    array = as_points(array, f"{path}: points")
    check_coordinates(array, f"{path}: points")
    return array


def case_info(case: Case, *, voxel_spacing_mm=None) -> dict:
    """Volumes and sanity checks of a case (``liverplan info``).

    Each structure has its ``mesh_volume_ml`` (enclosed by its surface) and, for the liver
    and tumours, its ``voxel_volume_ml``: voxel count times voxel volume of the labelmap
    that ``plan`` counts (the case's label image, else the meshes voxelised at
    ``voxel_spacing_mm``, default 1 mm). The two differ by the voxel rounding.
    """
    from ..kernels.geometry import edge_counts, enclosed_volume_mm3, region_volumes_mm3

    label = case.labelmap(voxel_spacing_mm)
    array = sitk.GetArrayViewFromImage(label)
    voxel_ml = float(np.prod(label.GetSpacing())) / 1000.0
    counts_of = np.bincount(array.ravel(), minlength=FIRST_TUMOUR_VALUE + len(case.tumours))
    rows, problems = [], []
    structures = [("liver", case.liver, int(counts_of[LIVER_VALUE:].sum()))]
    structures += [(f"tumour {i + 1}", t, int(counts_of[FIRST_TUMOUR_VALUE + i])) for i, t in enumerate(case.tumours)]
    structures += [(name, mesh, None) for name, mesh in case.vessels.items()]
    for structure, mesh, voxels in structures:
        counts = edge_counts(mesh)
        closed = counts["boundary"] == 0 and counts["non_manifold"] == 0
        rows.append({
            "structure": structure,
            "mesh_volume_ml": enclosed_volume_mm3(mesh) / 1000.0,
            "voxel_volume_ml": None if voxels is None else voxels * voxel_ml,
            "triangles": int(mesh.GetNumberOfPolys()),
            "regions": int(len(region_volumes_mm3(mesh))),
            "closed": bool(closed),
            "boundary_edges": counts["boundary"],
            "non_manifold_edges": counts["non_manifold"],
        })
        if not closed and (structure == "liver" or structure.startswith("tumour")):
            problems.append(f"{structure} surface is not closed ({counts['boundary']} boundary edges): volumes are unreliable")
    if not case.tumours:
        problems.append("no tumour found: name the tumour file '*tumour*' or '*tumor*', or say it in case.json")
    segments = None
    if case.segments is not None:
        values = np.bincount(sitk.GetArrayViewFromImage(case.segments).ravel(), minlength=9)
        segment_ml = float(np.prod(case.segments.GetSpacing())) / 1000.0
        segments = {f"S{n}": float(values[n]) * segment_ml for n in range(1, 9) if values[n]}
    return {
        "name": case.name, "structures": rows, "problems": problems, "sources": dict(case.sources),
        "voxel_spacing_mm": [float(s) for s in label.GetSpacing()],
        "voxels_from": "label image" if case.liver_label is not None else "meshes voxelised",
        "couinaud_segments_ml": segments, "warnings": list(case.warnings),
    }
