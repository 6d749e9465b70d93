"""What the names of files and segments say they hold: the naming conventions of case folders.

Pure functions of names (and, for :func:`is_dicom_file`, of a file's first bytes), shared by
the layout inference (:mod:`liverplan.cases.layouts`) and the readers of segmented images
(:mod:`liverplan.cases.casefiles`).
"""

from __future__ import annotations

import re
from pathlib import Path

from ..errors import InputError

__all__ = [
    "COUINAUD",
    "FILE_ROLES",
    "LABEL_CONVENTIONS",
    "STRUCTURES",
    "is_dicom_file",
    "parse_labels",
    "role_of_name",
    "structure_of_label",
]

#: Roles of whole files. "labels": a multi-structure label image (its ``labels`` say which).
FILE_ROLES = ("liver", "tumour", "portal", "hepatic", "vessels", "segment", "labels", "cyst")
COUINAUD = tuple(f"S{n}" for n in range(1, 9))
#: Structures a label value can be: the single-structure roles and Couinaud segments S1..S8.
STRUCTURES = ("liver", "tumour", "portal", "hepatic", "vessels", "cyst", *COUINAUD, "ignored")
#: Built-in label conventions, by name: structure -> label values.
LABEL_CONVENTIONS = {
    "task03": {"liver": (1,), "tumour": (2,)},
    "msd-liver": {"liver": (1,), "tumour": (2,)},
    "lits": {"liver": (1,), "tumour": (2,)},
    "task08": {"vessels": (1,), "tumour": (2,)},
    "msd-hepaticvessel": {"vessels": (1,), "tumour": (2,)},
    "couinaud": {name: (n,) for n, name in enumerate(COUINAUD, start=1)},
    "liverplan": {"liver": (1,), "tumour": tuple(range(2, 256))},
}
_MESH_SUFFIXES = (".vtk", ".vtp", ".stl", ".ply", ".obj")
_IMAGE_SUFFIXES = (".seg.nrrd", ".nrrd", ".nhdr", ".nii.gz", ".nii", ".mha", ".mhd")
# Files a case folder may hold that are no structure (plan inputs, notes, raw halves).
_NOT_STRUCTURES = re.compile(r"(\.(json|txt|md|html|pdf|csv|raw|zraw|gz\.raw)|^(license|readme|copying)(\..*)?)$", re.I)
_SEGMENT_SUFFIX = ".seg.nrrd"


# ----------------------------------------------------------------------------- labels


def parse_labels(spec) -> dict[str, tuple[int, ...]]:
    """Structure -> label values from ``"liver=1,tumour=2"``, a convention name, or a dict.

    ``"tumour=2-9"`` is a range, ``"tumour=2,tumour=3"`` two values of one structure,
    ``"ignored=3"`` a value to leave out (another organ). Structures are those of
    :data:`STRUCTURES` (``tumor`` is read as ``tumour``).
    """
    if isinstance(spec, dict):
        items = [(str(k), v if isinstance(v, list | tuple) else [v]) for k, v in spec.items()]
    else:
        text = str(spec).strip()
        if text.lower() in LABEL_CONVENTIONS:
            return dict(LABEL_CONVENTIONS[text.lower()])
        if "=" not in text:
            raise InputError(
                f"labels {text!r}: expected STRUCTURE=VALUE pairs (liver=1,tumour=2) or one of "
                f"{', '.join(LABEL_CONVENTIONS)}"
            )
        items = []
        for part in filter(None, (p.strip() for p in text.split(","))):
            name, _, value = part.partition("=")
            low, _, high = value.strip().partition("-")
            try:
                values = list(range(int(low), int(high or low) + 1))
            except ValueError:
                raise InputError(f"labels: {part!r} is not STRUCTURE=VALUE (or VALUE-VALUE)") from None
            items.append((name.strip(), values))
    mapping: dict[str, list[int]] = {}
    for name, values in items:
        key = {"tumor": "tumour", "vessel": "vessels", "ignore": "ignored"}.get(name.lower(), name.lower())
        key = key.upper() if re.fullmatch(r"s[1-8]", key) else key
        if key not in STRUCTURES:
            raise InputError(f"labels: unknown structure {name!r}; use {', '.join(STRUCTURES)}")
        for value in values:
            if not 1 <= int(value) <= 65535:
                raise InputError(f"labels: {name}={value}: label values are 1..65535 (0 is background)")
        mapping.setdefault(key, []).extend(int(v) for v in values)
    seen: dict[int, str] = {}
    for key, values in mapping.items():
        for value in values:
            if value in seen and seen[value] != key:
                raise InputError(f"labels: value {value} is given to both {seen[value]} and {key}")
            seen[value] = key
    return {k: tuple(sorted(set(v))) for k, v in mapping.items()}


# ----------------------------------------------------------------------------- names

# (layout, pattern on the lower-case file stem, role, Couinaud segment group or None)
_NAMED = (
    ("totalsegmentator", r"liver_tumor", "tumour"),
    ("totalsegmentator", r"liver_vessels", "vessels"),
    ("totalsegmentator", r"liver_segment_([1-8])", "segment"),
    ("totalsegmentator", r"portal_vein_and_splenic_vein", "portal"),
    ("lits", r"segmentation-\d+", "labels:lits"),
    ("lits", r"volume-\d+", "ct"),
    ("msd-task03", r"liver_\d+", "labels:task03"),
    ("msd-task08", r"hepaticvessel_\d+", "labels:task08"),
    ("3d-ircadb", r"livertumou?rs?_?\d*", "tumour"),
    ("3d-ircadb", r"portalvein", "portal"),
    ("3d-ircadb", r"venoussystem", "hepatic"),
    ("3d-ircadb", r"livercysts?_?\d*", "cyst"),
    ("3d-ircadb", r"(venacava|artery|hepaticartery|biliarysystem|gallbladder|surrenalgland.*)", "ignore"),
)
_SUBSTRINGS = (
    ("tumour", re.compile(r"tumou?r|lesion|metasta", re.I)),
    ("portal", re.compile(r"portal", re.I)),
    ("hepatic", re.compile(r"hepatic", re.I)),
    ("cyst", re.compile(r"cyst", re.I)),
    ("vessels", re.compile(r"vessel", re.I)),
    ("segments", re.compile(r"couinaud|segments", re.I)),
)
_LIVER = re.compile(r"liver|parenchyma", re.I)
# Structures the plan does not use, whose names would otherwise read as vessels.
_NOT_PLANNED = re.compile(r"arter|bil(e|iary)|gall|vena_?cava|ivc", re.I)
# Intensity images kept beside the masks (the CT, nnU-Net's case_0000): no structure.
_CT_NAMES = re.compile(r"(ct|image|volume|imaging|.*_0000)", re.I)


def _suffix(name: str, known) -> str | None:
    lower = name.lower()
    return next((s for s in known if lower.endswith(s)), None)


def _stem(name: str) -> str:
    suffix = _suffix(name, _MESH_SUFFIXES + _IMAGE_SUFFIXES + (".dcm",))
    return name[: -len(suffix)] if suffix else name


def role_of_name(name: str) -> tuple[str | None, str, list[str]]:
    """(role, layout, other candidate roles) of a file name; role None: not a structure.

    Roles here also include ``"labels:<convention>"``, ``"segment:<n>"``, ``"ct"`` and
    ``"ignore"``; ``"segments"`` is a Couinaud label image (values 1..8).
    """
    stem = _stem(name).lower()
    if stem == "liver":
        return "liver", "", []  # every layout's name for the liver: says no layout
    for layout, pattern, role in _NAMED:
        match = re.fullmatch(pattern, stem)
        if match:
            if role == "segment":
                return f"segment:{match.group(1)}", layout, []
            return role, layout, []
    if _NOT_PLANNED.search(stem):
        return "ignore", "named-files", []
    found = [role for role, pattern in _SUBSTRINGS if pattern.search(stem)]
    if set(found) in ({"hepatic", "vessels"}, {"portal", "vessels"}):
        # "hepatic_vessels" are the liver's vessels (MSD's word), "portal_vessels" the portal tree.
        found = ["vessels" if "hepatic" in found else "portal"]
    if len(found) > 1:
        return None, "named-files", found
    if found:
        return found[0], "named-files", []
    if _LIVER.search(stem):
        return "liver", "named-files", []
    if _CT_NAMES.fullmatch(stem):
        return "ct", "named-files", []
    return None, "named-files", []


def structure_of_label(text: str) -> str | None:
    """The structure a segment name says ("Liver", "Tumor 1", "S5", "Couinaud 5"); "?" if two."""
    match = re.fullmatch(r"\s*(?:s|couinaud\s*(?:segment)?|liver\s*segment|segment)\s*_?([1-8])\s*", text, re.I)
    if match and not re.fullmatch(r"\s*segment\s*_?[1-8]\s*", text, re.I):
        return f"S{match.group(1)}"  # "Segment_1" is Slicer's default name: no structure
    found = [role for role, pattern in _SUBSTRINGS if role != "segments" and pattern.search(text)]
    if len(found) > 1:
        return "?"
    if found:
        return found[0]
    return "liver" if _LIVER.search(text) else None


def is_dicom_file(path: Path) -> bool:
    """True for a ``.dcm`` file or a file with the DICOM preamble (``DICM`` at byte 128)."""
    if path.suffix.lower() == ".dcm":
        return True
    try:
        with open(path, "rb") as handle:
            handle.seek(128)
            return handle.read(4) == b"DICM"
    except OSError:
        return False
