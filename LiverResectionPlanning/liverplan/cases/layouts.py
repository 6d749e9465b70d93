"""Case folders as users have them: layouts, the ``case.json`` manifest, and the Case they give.

A case folder is read in two steps:

1. :func:`infer_manifest` names every file and its role (liver, tumour, portal, hepatic,
   vessels, Couinaud segment, multi-structure label image, cyst) from the folder's
   *layout*; a ``case.json`` in the folder (:data:`MANIFEST_FILE`) replaces the inference.
   An ambiguous folder (two livers, a file matching two roles, a label value without a
   role) is refused with the candidates and the manifest that resolves it.
2. :func:`liverplan.cases.casefiles.case_from_manifest` reads the files into a :class:`liverplan.Case`.

Recognised layouts (each by explicit file names, never by a substring alone):

================  =============================================================================
totalsegmentator  ``liver.nii.gz``, ``liver_tumor.nii.gz``, ``liver_vessels.nii.gz``,
                  ``liver_segment_1.nii.gz`` .. ``liver_segment_8.nii.gz`` (Couinaud segments);
                  TotalSegmentator's other organ files are listed as ignored
msd-task03        ``liver_N.nii.gz`` label image: 1 liver, 2 tumour (Decathlon Task03 Liver)
lits              ``segmentation-N.nii``: 1 liver, 2 tumour (``volume-N.nii``, the CT, ignored)
msd-task08        ``hepaticvessel_N.nii.gz``: 1 vessel, 2 tumour (Task08 HepaticVessel; the
                  liver comes from another file, e.g. TotalSegmentator's ``liver.nii.gz``)
3d-ircadb         ``liver``, ``livertumor01`` .., ``portalvein``, ``venoussystem`` masks, meshes
                  or DICOM series folders (``MASKS_DICOM/liver/image_0`` ..; a patient folder
                  is read from its ``MASKS_DICOM``); ``livercyst01`` .. cysts; other organs ignored
slicer-seg        one Slicer ``.seg.nrrd``; its segment names say the structures
dicom-seg         a DICOM Segmentation object (``.dcm``); segment terminology or labels say
                  the structures (:mod:`liverplan.cases.casefiles`, needs ``liverplan[dicom]``)
named-files       meshes or masks named ``*liver*``, ``*tumour*`` / ``*tumor*`` / ``*lesion*``,
                  ``*portal*``, ``*hepatic*``, ``*cyst*`` (the folder liver-case-a uses)
================  =============================================================================

A single label image of any name is read with ``labels=`` (``--labels`` on the command
line): ``"liver=1,tumour=2"``, ranges ``"tumour=2-9"``, Couinaud segments ``"S1=1,...,S8=8"``,
or a built-in convention by name (:data:`LABEL_CONVENTIONS`).

Tumours are numbered by decreasing volume (voxel count for label images, enclosed volume
for meshes), ties by centroid (x, then y, then z). A tumour label image gives one tumour
per label value and per connected component (26-connected): a binary mask with 7 blobs
is 7 tumours; a mesh gives one tumour per closed component.

Frames: images are read in their own physical space (LPS, mm); mesh coordinates are in
the manifest's ``frame`` (``"LPS"``, Slicer's default for model files, or ``"RAS"``).
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import InputError
from .case import Case
from .casefiles import case_from_manifest
from .names import (
    _IMAGE_SUFFIXES,
    _MESH_SUFFIXES,
    _NOT_STRUCTURES,
    _SEGMENT_SUFFIX,
    COUINAUD,
    FILE_ROLES,
    LABEL_CONVENTIONS,
    STRUCTURES,
    _suffix,
    is_dicom_file,
    parse_labels,
    role_of_name,
    structure_of_label,
)

__all__ = [
    "MANIFEST_FILE",
    "LABEL_CONVENTIONS",
    "STRUCTURES",
    "CaseFile",
    "Manifest",
    "parse_labels",
    "infer_manifest",
    "read_manifest",
    "manifest_for_files",
    "read_case",
    "read_case_files",
]

log = logging.getLogger(__name__)

MANIFEST_FILE = "case.json"
_EXAMPLE = (
    '{"frame": "LPS", "units": "mm", "files": [{"path": "liver.nii.gz", "role": "liver"}, '
    '{"path": "tumours.nii.gz", "role": "tumour"}, '
    '{"path": "labels.nii.gz", "role": "labels", "labels": {"liver": [1], "tumour": [2]}}]}'
)


@dataclass(frozen=True)
class CaseFile:
    """One file of a case and what it holds.

    Attributes
    ----------
    path : str
        File path, relative to the case folder (or absolute).
    role : str
        One of ``FILE_ROLES``.
    labels : dict of str -> tuple of int, optional
        Role "labels": structure (:data:`STRUCTURES`) -> its label values. Other roles:
        the values that count (default: every non-zero value).
    segment : int, optional
        Role "segment": the Couinaud segment number (1..8).
    why : str
        How the file was recognised (for ``liverplan info``).
    """

    path: str
    role: str
    labels: dict | None = None
    segment: int | None = None
    why: str = ""

    def to_dict(self) -> dict:
        entry = {"path": self.path, "role": self.role}
        if self.labels is not None:
            entry["labels"] = {k: list(v) for k, v in self.labels.items()}
        if self.segment is not None:
            entry["segment"] = self.segment
        if self.why:
            entry["why"] = self.why
        return entry


@dataclass(frozen=True)
class Manifest:
    """What a case folder holds (the ``case.json`` format; see the module docstring).

    Attributes
    ----------
    folder : str
        The case folder (relative file paths are relative to it).
    layout : str
        The recognised layout(s), e.g. ``"totalsegmentator"`` (``"manifest"`` when read from
        ``case.json``).
    files : tuple of CaseFile
    frame : "LPS" or "RAS"
        Frame of the mesh files' coordinates (images carry their own, LPS).
    units : "mm"
    ignored : tuple of str
        Files seen and not used, each with the reason.
    """

    folder: str
    layout: str
    files: tuple[CaseFile, ...]
    frame: str = "LPS"
    units: str = "mm"
    ignored: tuple[str, ...] = field(default_factory=tuple)

    def to_dict(self) -> dict:
        return {
            "format": "liverplan-case",
            "version": 1,
            "layout": self.layout,
            "frame": self.frame,
            "units": self.units,
            "files": [f.to_dict() for f in self.files],
            "ignored": list(self.ignored),
        }

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=1)

    def path_of(self, entry: CaseFile) -> Path:
        path = Path(entry.path)
        return path if path.is_absolute() else Path(self.folder) / path


# ----------------------------------------------------------------------------- inference


def _refuse(folder, problem: str, candidates: list[str]) -> InputError:
    listing = "\n".join(f"  {c}" for c in candidates)
    return InputError(
        f"{folder}: {problem}:\n{listing}\nSay which file is which in {Path(folder) / MANIFEST_FILE} "
        f"(`liverplan info {folder} --manifest` prints a draft to correct), e.g.\n  {_EXAMPLE}"
    )


def _classify(path: Path, labels) -> tuple[CaseFile | None, str, str | None, list[str]]:
    """(entry or None, layout, reason when ignored, ambiguity candidates) of one file."""
    name = path.name
    if _suffix(name, (_SEGMENT_SUFFIX,)):
        import SimpleITK as sitk

        from .io import segment_names

        header = sitk.ImageFileReader()  # the segment names only: the voxels are read once, later
        header.SetFileName(str(path))
        try:
            header.ReadImageInformation()
        except RuntimeError as exc:
            raise InputError(f"{path}: could not be read as a Slicer segmentation ({str(exc).strip()[-200:]})") from None
        mapping = _mapping_from_names(segment_names(header), path)
        return CaseFile(name, "labels", mapping, why="Slicer segmentation: segment names"), "slicer-seg", None, []
    is_mesh = _suffix(name, _MESH_SUFFIXES) is not None
    is_image = _suffix(name, _IMAGE_SUFFIXES) is not None or path.is_dir()  # a folder: a DICOM series
    if not (is_mesh or is_image):
        if is_dicom_file(path):
            from .casefiles import dicom_seg_labels

            try:
                import pydicom  # noqa: F401
            except ImportError:
                return None, "dicom", "a DICOM file: pip install 'liverplan[dicom]' to read DICOM SEG", []
            mapping = dicom_seg_labels(path)
            if mapping is None:
                return None, "dicom", "a DICOM file that is not a Segmentation (SEG) object", []
            return CaseFile(name, "labels", mapping, why="DICOM SEG: segment terminology"), "dicom-seg", None, []
        return None, "", "not a mesh, label image or DICOM file", []
    role, layout, others = role_of_name(name)
    if others:
        return None, layout, None, [f"{name}: its name matches {' and '.join(others)}"]
    if role in (None, "ct", "ignore"):
        if is_image and labels is not None and role is None:
            return CaseFile(name, "labels", parse_labels(labels), why="--labels"), "label-image", None, []
        reason = {"ct": "an intensity (CT) image, not a label image", "ignore": f"not a liver structure ({layout})"}
        return None, layout, reason.get(role, "its name says no liver structure"), []
    if role.startswith("segment:"):
        return CaseFile(name, "segment", segment=int(role.split(":")[1]), why=f"{layout}: file name"), layout, None, []
    if role == "segments":
        if is_mesh:
            return None, layout, "Couinaud segments must be a label image", []
        return CaseFile(name, "labels", dict(LABEL_CONVENTIONS["couinaud"]), why="Couinaud label image 1..8"), layout, None, []
    if role.startswith("labels:"):
        if is_mesh:
            return None, layout, "a mesh with a label-image name", []
        convention = role.split(":")[1]
        mapping = parse_labels(labels) if labels is not None else dict(LABEL_CONVENTIONS[convention])
        return CaseFile(name, "labels", mapping, why=f"{layout} convention" if labels is None else "--labels"), layout, None, []
    if role == "liver" and is_image and labels is not None:
        return CaseFile(name, "labels", parse_labels(labels), why="--labels"), "label-image", None, []
    return CaseFile(name, role, why=f"{layout or 'liver'}: file name"), layout, None, []


def _mapping_from_names(names: dict[str, int], path) -> dict[str, tuple[int, ...]]:
    mapping: dict[str, list[int]] = {}
    for segment, value in names.items():
        structure = structure_of_label(segment)
        if structure == "?":
            raise InputError(f"{path}: segment {segment!r} matches several structures: rename it")
        # A named segment of no liver structure (another organ) is known, and left out.
        mapping.setdefault(structure or "ignored", []).append(int(value))
    return {k: tuple(sorted(v)) for k, v in mapping.items()}


def is_dicom_series(folder: Path) -> bool:
    """True for a folder of DICOM slices (3D-IRCADb's ``MASKS_DICOM/liver/image_0`` ...)."""
    first = next((p for p in sorted(folder.iterdir()) if p.is_file() and not p.name.startswith(".")), None)
    return first is not None and is_dicom_file(first)


def _files_of(folder: Path) -> list[Path]:
    """The candidate files of a case folder; its DICOM series folders count as files."""
    skip = {MANIFEST_FILE, "plan-parameters.json", "branches.json", "status.json"}
    found = [
        p for p in folder.iterdir()
        if not p.name.startswith(".") and p.name not in skip and (
            (p.is_file() and not _NOT_STRUCTURES.search(p.name)) or (p.is_dir() and is_dicom_series(p)))
    ]
    return sorted(found)


def infer_manifest(folder, *, labels=None, strict: bool = True) -> Manifest:
    """The manifest of a case folder: its ``case.json`` if there is one, else inferred.

    Parameters
    ----------
    folder : path
    labels : str or dict, optional
        Label values of the folder's multi-structure label image (:func:`parse_labels`).
    strict : bool
        False: return a draft even for an ambiguous folder (a file of two roles gets the
        role ``"tumour or portal"``, which ``case.json`` refuses until one is chosen).

    Raises
    ------
    InputError
        Not a folder, no liver, or an ambiguous folder (the message lists the candidates
        and a manifest that resolves them).
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"{folder}: not a folder (a case is a folder of liver/tumour/vessel files)")
    if (folder / MANIFEST_FILE).is_file():
        if labels is not None:
            raise InputError(f"{folder / MANIFEST_FILE} names the files: give the label values there, not with --labels")
        return read_manifest(folder / MANIFEST_FILE)
    entries, layouts, ambiguous, ignored = [], [], [], {}
    masks = next((p for p in folder.iterdir() if p.is_dir() and p.name.lower() == "masks_dicom"), None)
    if masks is not None and not _files_of(folder):
        # A 3D-IRCADb patient folder: the structures are the series in MASKS_DICOM.
        folder = masks
    for path in _files_of(folder):
        entry, layout, reason, candidates = _classify(path, labels)
        ambiguous += candidates
        if candidates and not strict:
            roles = role_of_name(path.name)[2]
            entry = CaseFile(path.name, " or ".join(roles), why="its name matches two roles: choose one")
        if entry is None:
            if reason:
                ignored.setdefault(reason, []).append(path.name)
            continue
        entries.append(entry)
        if layout and layout not in layouts:
            layouts.append(layout)
    # One line per reason: a TotalSegmentator folder has a hundred other organs, a CT series hundreds of slices.
    notes = tuple(
        f"{', '.join(names[:8])}{f' and {len(names) - 8} more' if len(names) > 8 else ''}: {reason}"
        for reason, names in ignored.items()
    )
    manifest = Manifest(str(folder), "+".join(layouts) or "named-files", tuple(entries), ignored=notes)
    if strict and ambiguous:
        raise _refuse(folder, "a file matches two roles", ambiguous)
    if strict:
        check_manifest(manifest)
    return manifest


def check_manifest(manifest: Manifest) -> None:
    """Refuse a manifest with no liver, two livers, or two files for one segment or vessel."""
    folder = manifest.folder
    livers = [f for f in manifest.files if f.role == "liver" or (f.role == "labels" and "liver" in (f.labels or {}))]
    meshes = [f for f in livers if _suffix(f.path, _MESH_SUFFIXES)]
    images = [f for f in livers if not _suffix(f.path, _MESH_SUFFIXES)]
    if len(meshes) > 1 or len(images) > 1:
        raise _refuse(folder, "two liver files (keep one, or name the one to use)", [f"{f.path} ({f.why})" for f in livers])
    segments = [f for f in manifest.files if f.role == "segment"]
    segments += [f for f in manifest.files if f.role == "labels" and set(f.labels or ()) & set(COUINAUD)]
    if not livers and not segments:
        seen = [f"{f.path}: {f.role}" for f in manifest.files] + list(manifest.ignored)
        raise _refuse(folder, "no liver file found (expected e.g. liver.nii.gz or liver.vtk; "
                       "a label image of several structures needs --labels)", seen or ["(no file)"])
    numbers = [f.segment for f in manifest.files if f.role == "segment"]
    if len(numbers) != len(set(numbers)):
        raise _refuse(folder, "two files for one Couinaud segment", [f"{f.path}: S{f.segment}" for f in segments])
    for role in ("portal", "hepatic", "vessels"):
        same = [f for f in manifest.files if f.role == role]
        if len(same) > 1:
            raise _refuse(folder, f"two {role} files (keep one, or name the one to use)", [f.path for f in same])
    for role in ("tumour",):
        kinds = {bool(_suffix(f.path, _MESH_SUFFIXES)) for f in manifest.files if f.role == role}
        if len(kinds) > 1:
            raise _refuse(
                folder, "tumours given both as meshes and as label images (keep one kind)",
                [f.path for f in manifest.files if f.role == role],
            )


def read_manifest(path) -> Manifest:
    """A ``case.json`` manifest, checked (every file exists, roles and labels are known)."""
    path = Path(path)
    try:
        document = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"{path}: not a valid JSON case manifest ({exc})") from None
    if not isinstance(document, dict) or not isinstance(document.get("files"), list):
        raise InputError(f"{path}: a case manifest is an object with a 'files' list, e.g. {_EXAMPLE}")
    frame = str(document.get("frame", "LPS")).upper()
    if frame not in ("LPS", "RAS"):
        raise InputError(f"{path}: frame must be 'LPS' or 'RAS', got {document.get('frame')!r}")
    if str(document.get("units", "mm")) != "mm":
        raise InputError(f"{path}: units must be 'mm' (convert the files to millimetres)")
    entries = []
    for index, item in enumerate(document["files"]):
        where = f"{path}: files[{index}]"
        if not isinstance(item, dict) or not isinstance(item.get("path"), str) or item.get("role") not in FILE_ROLES:
            raise InputError(f"{where}: needs 'path' (a string) and 'role' (one of {', '.join(FILE_ROLES)})")
        file_path = Path(item["path"]) if Path(item["path"]).is_absolute() else path.parent / item["path"]
        if not (file_path.is_file() or (file_path.is_dir() and is_dicom_series(file_path))):
            raise InputError(f"{where}: {file_path} does not exist (or is a folder without DICOM slices)")
        labels = item.get("labels")
        if labels is not None:
            if not isinstance(labels, dict):
                raise InputError(f"{where}: 'labels' is an object of structure -> [values]")
            labels = parse_labels(labels)
        elif item["role"] == "labels":
            raise InputError(f"{where}: a 'labels' file needs its 'labels' (structure -> [values])")
        segment = item.get("segment")
        if item["role"] == "segment" and (not isinstance(segment, int) or not 1 <= segment <= 8):
            raise InputError(f"{where}: a 'segment' file needs 'segment': 1..8")
        entries.append(CaseFile(item["path"], item["role"], labels, segment, why="case.json"))
    manifest = Manifest(str(path.parent), "manifest", tuple(entries), frame=frame)
    check_manifest(manifest)
    return manifest


def manifest_for_files(*, liver, tumours=(), portal=None, hepatic=None, labels=None) -> Manifest:
    """The manifest of explicit files (the command line's ``--liver/--tumour/...``).

    Each file may be a mesh or a label image; with ``labels`` the liver file is a
    multi-structure label image with those values.
    """
    entries = []
    for role, paths in (("liver", [liver]), ("tumour", list(tumours)), ("portal", [portal]), ("hepatic", [hepatic])):
        for path in paths:
            if path is None:
                continue
            path = Path(path).resolve()
            if not path.is_file():
                raise InputError(f"{path}: file not found (--{role})")
            several = _suffix(path.name, (_SEGMENT_SUFFIX,)) or (path.is_file() and is_dicom_file(path))
            if several or (role == "liver" and labels is not None):
                entry, _, _, _ = _classify(path, labels)
                if entry is None or entry.role != "labels":
                    raise InputError(f"{path}: --labels needs a label image")
                entries.append(CaseFile(str(path), "labels", entry.labels, why=f"--{role} {entry.why}"))
            else:
                entries.append(CaseFile(str(path), role, why=f"--{role}"))
    manifest = Manifest(str(Path(liver).resolve().parent), "files", tuple(entries))
    check_manifest(manifest)
    return manifest


# ----------------------------------------------------------------------------- reading


def read_case(folder, *, name: str | None = None, min_region_ml: float = 0.001, labels=None,
              frame: str | None = None) -> Case:
    """Read a patient folder into a :class:`Case`.

    The folder's files are recognised by its layout or named by its ``case.json``
    (:mod:`liverplan.cases.layouts`: TotalSegmentator, MSD / LiTS, 3D-IRCADb, Slicer
    ``.seg.nrrd``, DICOM SEG, or meshes and masks named ``*liver*``, ``*tumour*``,
    ``*portal*``, ``*hepatic*``; cysts are ignored). A labelmap-only case gets its meshes
    from :func:`liverplan.kernels.geometry.surface_from_label`. Regions of the liver mesh enclosing less than
    ``min_region_ml`` (zero-volume slivers, a real-data quirk) are dropped.

    Parameters
    ----------
    labels : str or dict, optional
        Label values of a multi-structure label image (``"liver=1,tumour=2"`` or a
        convention name: :func:`liverplan.cases.layouts.parse_labels`).
    frame : "lps" or "ras", optional
        Frame of the mesh files (default: the manifest's, LPS unless ``case.json`` says).

    Raises
    ------
    InputError
        The folder is missing, has no liver, is ambiguous, or a file is unusable.
    """
    manifest = infer_manifest(folder, labels=labels)
    return case_from_manifest(manifest, name=name or Path(folder).name, min_region_ml=min_region_ml, frame=frame)




def read_case_files(*, liver, tumours=(), portal=None, hepatic=None, name: str | None = None,
                    min_region_ml: float = 0.001, labels=None, frame: str | None = None) -> Case:
    """A case from explicit files (the command line's ``--liver/--tumour/...``): meshes or label images."""
    manifest = manifest_for_files(liver=liver, tumours=tumours, portal=portal, hepatic=hepatic, labels=labels)
    case_name = name or Path(liver).parent.name or "case"
    return case_from_manifest(manifest, name=case_name, min_region_ml=min_region_ml, frame=frame)
