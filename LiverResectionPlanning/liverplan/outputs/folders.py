"""The output folder of a plan: plan.json, meshes, masks and the report.

Files written (together or not at all: every file goes to a hidden staging folder inside
the output folder first, and only when all are complete do they replace the earlier
run's files, plan.json last; an earlier run's outputs that this run does not write, such
as report.html under ``--no-report``, are removed, and files liverplan did not write are
left alone)::

    plan.json               the plan (docs/plan-format.md)
    resection_surface.vtp   the resection surface with the DistanceToTumour_mm array
    contour.vtp             the smoothed resection contour (closed polyline)
    resected.nrrd           mask of the resected parenchyma (and tumours), liver grid
    remnant.nrrd            mask of the remnant parenchyma
    resection_surface_N.vtp resection N's surface (N >= 2, plans with several resections)
    resections.nrrd         label r + 1 where resection r removes the voxel (the first that does; several)
    report.html             metrics, renders, remnant against clinical thresholds
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from ..cases.io import write_image, write_mesh, write_text
from ..errors import InputError
from ..kernels.geometry import polydata_from_arrays

__all__ = ["check_output_folder", "prepare_output_folder", "write_plan_outputs", "contour_polydata", "staged_outputs", "PLAN_OUTPUTS"]

#: Every file a plan folder may hold (removed under --force when this run does not write it).
PLAN_OUTPUTS = (
    "plan.json", "resection_surface.vtp", "contour.vtp", "resected.nrrd", "remnant.nrrd", "resections.nrrd", "report.html",
)
#: The list of the files the last run wrote (so that stale ones can be told apart).
MANIFEST = ".liverplan-outputs.json"
_STAGING_PREFIX = ".liverplan-staging-"

def check_output_folder(folder, *, force: bool = False) -> None:
    """Refuse an output folder that :func:`prepare_output_folder` could not use (creates nothing)."""
    folder = Path(folder)
    too_long = [part for part in folder.parts if len(os.fsencode(part)) > 255]
    if too_long:
        raise InputError(f"{folder}: a folder name of {len(os.fsencode(too_long[0]))} bytes is too long (at most 255); "
                         "choose a shorter --out")
    existing = folder
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if existing.exists() and not existing.is_dir():
        raise InputError(f"{existing}: is a file, not a folder, so {folder} cannot be made; choose another --out")
    try:
        # A real probe: permission bits say nothing for root or on a read-only file system.
        Path(tempfile.mkdtemp(prefix=_STAGING_PREFIX, dir=existing)).rmdir()
    except OSError as exc:
        raise InputError(f"{existing}: not writable ({exc.strerror}), so the outputs cannot be written; "
                         "choose another --out") from None
    if existing == folder and any(p for p in folder.iterdir() if not p.name.startswith(_STAGING_PREFIX)) and not force:
        raise InputError(f"{folder}: the output folder is not empty; choose another --out or pass --force to overwrite")


def prepare_output_folder(folder, *, force: bool = False) -> Path:
    """Create ``folder``; refuse a non-empty one unless ``force`` (nothing is overwritten silently)."""
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise InputError(f"{folder}: exists and is not a folder; choose another --out")
    if folder.is_dir() and any(folder.iterdir()) and not force:
        raise InputError(f"{folder}: the output folder is not empty; choose another --out or pass --force to overwrite")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"{folder}: cannot create the output folder ({exc.strerror}); choose another --out") from None
    if not os.access(folder, os.W_OK | os.X_OK):
        raise InputError(f"{folder}: the output folder is not writable; choose another --out")
    for stale in folder.glob(f"{_STAGING_PREFIX}*"):
        # Left by a run that was killed while writing.
        shutil.rmtree(stale, ignore_errors=True)
    return folder


@contextlib.contextmanager
def staged_outputs(folder, *, known=PLAN_OUTPUTS) -> Iterator[Path]:
    """Yield a staging folder; on success its files replace the output folder's.

    Files are moved in with ``os.replace`` (atomic each, no copy, so a full disk cannot
    strike half-way), ``plan.json`` last and the earlier ``plan.json`` first: a folder
    that holds a plan.json holds the files of that plan. An earlier run's outputs (the
    names in ``known`` and in the manifest) that this run did not write are removed. On
    failure the staging folder is removed and the output folder is left as it was.
    """
    folder = Path(folder)
    staging = Path(tempfile.mkdtemp(prefix=_STAGING_PREFIX, dir=folder))
    try:
        try:
            yield staging
        except InputError as exc:
            # Name the output folder, not the hidden staging folder inside it.
            raise InputError(str(exc).replace(str(staging), str(folder))) from None
        names = sorted(p.name for p in staging.iterdir())
        earlier = set(known) | set(_manifest(folder))
        for name in ["plan.json", *sorted(earlier - set(names))]:
            with contextlib.suppress(FileNotFoundError):
                (folder / name).unlink()
        for name in sorted(names, key=lambda n: n == "plan.json"):
            os.replace(staging / name, folder / name)
        write_text(folder / MANIFEST, json.dumps({"files": names}))
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def _manifest(folder: Path) -> list[str]:
    try:
        files = json.loads((folder / MANIFEST).read_text(encoding="utf-8"))["files"]
    except (OSError, ValueError, KeyError, TypeError):
        return []
    # Only plain names inside the folder: a manifest never reaches outside it.
    return [name for name in files if isinstance(name, str) and name == Path(name).name and not name.startswith(".")]


def contour_polydata(points) -> object:
    """A closed polyline through the contour points."""
    points = np.asarray(points, dtype=np.float64)
    line = np.concatenate([np.arange(len(points)), [0]])
    return polydata_from_arrays(points, lines=[line])


def write_plan_outputs(plan, case, folder, *, report: bool = True, render: bool = True) -> dict[str, Path]:
    """Write every output file of an evaluated plan into ``folder`` (which must exist).

    Returns
    -------
    dict of file name -> path of what was written.
    """
    from concurrent.futures import ThreadPoolExecutor

    folder = Path(folder)
    images = []
    if plan.volumetry is not None:
        images += [(plan.volumetry.resected_mask, "resected.nrrd"), (plan.volumetry.remnant_mask, "remnant.nrrd")]
    if getattr(plan.volumetry, "resection_label", None) is not None:
        images.append((plan.volumetry.resection_label, "resections.nrrd"))
    with staged_outputs(folder) as staging, ThreadPoolExecutor(max_workers=1) as writer:
        # SimpleITK compresses and writes without holding the GIL: the label images are
        # written beside the rest (VTK's writers and renders hold it), each file its own.
        # (Leaving the block waits for them before the staging folder is moved or removed.)
        pending = [writer.submit(write_image, image, staging / name) for image, name in images]
        plan.to_json(staging / "plan.json")
        if plan.surface_mesh is not None:
            write_mesh(plan.surface_mesh, staging / "resection_surface.vtp")
        write_mesh(contour_polydata(plan.contour_points), staging / "contour.vtp")
        # Plans with several resections: each further resection's surface, one label per resection.
        for number, resection in enumerate(plan.further_resections, start=2):
            if resection.surface_mesh is not None:
                write_mesh(resection.surface_mesh, staging / f"resection_surface_{number}.vtp")
        if report:
            from .report import write_report

            write_report(plan, case, staging / "report.html", render=render)
        for future in pending:
            future.result()  # the first write's error, if any
        names = [p.name for p in staging.iterdir() if not p.name.startswith(".")]
    order = [name for name in PLAN_OUTPUTS if name in names] + sorted(set(names) - set(PLAN_OUTPUTS))
    return {name: folder / name for name in order}
