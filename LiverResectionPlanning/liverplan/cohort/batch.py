"""Batch planning of a cohort: every case folder, in parallel, resumable.

``run_batch(cases_dir, out_dir)`` plans each case folder of ``cases_dir`` (a folder that
:func:`liverplan.cases.layouts.read_case` reads) into ``out_dir/<case>/``:

- PSR: :func:`liverplan.plan_resection` with automatic reference-point placement, or with
  the keywords of a per-case parameter file ``plan-parameters.json`` (any keyword of
  ``plan_resection``, e.g. ``{"p_internal": [..], "p_external": [..], "surface": "bspline"}``);
- AR (method ``"AR"``), when the case has vascular territories: a ``branches.json`` file
  mapping each segment name to its vessel points (``{"S5": [[x, y, z], ...], ...}``, LPS
  mm), classified by :func:`liverplan.planning.segments.vascular_territories`, planned by
  :func:`liverplan.planning.segments.anatomical_plan`;
- AR from Couinaud segments (method ``"AR-Couinaud"``), when the case has them
  (TotalSegmentator's ``liver_segment_N`` files, a label image with S1..S8):
  :func:`liverplan.planning.segments.couinaud_territories`, territory = segment.

Anatomical plans remove every territory within the PSR plan's margin threshold
(``margin_threshold_mm``, default 10 mm, ``--margin``) of a tumour, so both kinds of plan
are held to the same margin.

A case's output folder is the batch's own once it holds ``status.json`` (written first
as "running", last as "done"): a finished case is skipped by a second run (resume after an
interruption) unless ``force``; a folder the batch did not write (a plan made by hand) is
never overwritten without ``force``. A failing case is recorded with its reason and does
not stop the cohort.
``out_dir/measurements.csv`` gathers the per-case rows (the input of ``liverplan study``)
and ``out_dir/batch-summary.json`` the outcome of every case.

Work runs in worker processes (``workers``) or on a Dask distributed cluster
(``scheduler``: its address; dask is imported only then).
"""

from __future__ import annotations

import json
import logging
import traceback
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from ..errors import InputError, InvalidPlanError, LiverPlanError

__all__ = ["run_batch", "find_cases", "plan_case", "PARAMETER_FILE", "BRANCHES_FILE", "STATUS_FILE"]

log = logging.getLogger(__name__)

PARAMETER_FILE = "plan-parameters.json"
BRANCHES_FILE = "branches.json"
STATUS_FILE = "status.json"


def find_cases(cases_dir) -> list[Path]:
    """Sub-folders of ``cases_dir`` holding at least one file (sorted by name)."""
    cases_dir = Path(cases_dir)
    if not cases_dir.is_dir():
        raise InputError(f"{cases_dir}: not a folder (a cohort is a folder of case folders)")
    cases = sorted(p for p in cases_dir.iterdir() if p.is_dir() and not p.name.startswith(".") and any(p.iterdir()))
    if not cases:
        raise InputError(f"{cases_dir}: no case folders inside")
    return cases


def _read_json(path: Path, what: str) -> Any:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise InputError(f"{path}: the {what} is not valid JSON ({exc})") from None


def _anatomical_rows(case, case_dir: Path, out_dir: Path, spacing_mm, margin_mm: float, record: dict) -> list[dict]:
    """Rows of the anatomical plans the case allows (vascular "AR", Couinaud "AR-Couinaud")."""
    from ..cases.io import write_image
    from ..planning.segments import anatomical_plan, couinaud_territories, vascular_territories
    from .study import plan_rows

    label = case.labelmap(spacing_mm)
    kinds = []
    if (case_dir / BRANCHES_FILE).is_file():
        raw = _read_json(case_dir / BRANCHES_FILE, "branches file")
        if not isinstance(raw, dict) or not raw:
            raise InputError(f"{case_dir / BRANCHES_FILE}: expected an object of segment name -> [[x, y, z], ...]")
        kinds.append(("AR", "", lambda: vascular_territories(label, raw)))
    if case.segments is not None:
        kinds.append(("AR-Couinaud", "couinaud_", lambda: couinaud_territories(label, case.segments)))
    rows = []
    for method, prefix, territories_of in kinds:
        territories = territories_of()
        try:
            ar = anatomical_plan(territories, case.tumours, liver=case.liver, margin_mm=margin_mm, threshold_mm=margin_mm)
        except InvalidPlanError as exc:
            # No anatomical plan exists (e.g. tumours in every territory): the PSR plan stands.
            record[f"{method.lower().replace('-', '_')}_error"] = str(exc)
            continue
        write_image(territories.labelmap, out_dir / f"{prefix}territories.nrrd")
        write_image(ar.volumetry.resected_mask, out_dir / f"{prefix}ar_resected.nrrd")
        rows += plan_rows(case.name, method, ar.volumetry, ar.margins)
    return rows


def plan_case(case_dir, out_root, *, spacing_mm=None, force: bool = False, margin_mm: float | None = None) -> dict[str, Any]:
    """Plan one case folder into ``out_root/<case folder name>``; never raises.

    Parameters
    ----------
    force : bool
        Overwrite an output folder the batch did not write (no ``status.json``).
    margin_mm : float, optional
        Margin threshold of the PSR plan unless its parameter file sets one, and the margin
        of the anatomical plans (default 10 mm).

    Returns
    -------
    dict with ``case``, ``status`` ("done" or "failed"), ``error``, ``kind`` ("input",
    "invalid", "error"), ``rows`` (measurement rows) and ``summary``.
    """
    from ..cases.io import write_text
    from ..cases.layouts import read_case
    from ..outputs.folders import prepare_output_folder, write_plan_outputs
    from ..planning.planner import plan_resection
    from .study import plan_rows

    case_dir, out_root = Path(case_dir), Path(out_root)
    record: dict[str, Any] = {"case": case_dir.name, "status": "failed", "error": None, "kind": None, "rows": []}
    out_dir = out_root / case_dir.name
    try:
        if out_dir.is_dir() and any(out_dir.iterdir()) and not (out_dir / STATUS_FILE).is_file() and not force:
            raise InputError(
                f"{out_dir}: holds files the batch did not write (a plan made by hand?): "
                "move them, or pass --force to overwrite them"
            )
        case = read_case(case_dir)
        keywords = {}
        if (case_dir / PARAMETER_FILE).is_file():
            keywords = _read_json(case_dir / PARAMETER_FILE, "parameter file")
            if not isinstance(keywords, dict):
                raise InputError(f"{case_dir / PARAMETER_FILE}: expected an object of plan_resection keywords")
        if spacing_mm is not None:
            keywords.setdefault("spacing_mm", spacing_mm)
        if margin_mm is not None:
            keywords.setdefault("margin_threshold_mm", margin_mm)
        try:
            plan = plan_resection(case, **keywords)
        except TypeError as exc:  # an unknown keyword in the parameter file
            raise InputError(f"{case_dir / PARAMETER_FILE}: {exc}") from None
        plan.check_valid()
        out_dir = prepare_output_folder(out_dir, force=True)
        write_text(out_dir / STATUS_FILE, json.dumps(dict(record, status="running"), indent=1))
        write_plan_outputs(plan, case, out_dir, report=True, render=False)
        rows = plan_rows(case.name, "PSR", plan.volumetry, plan.margins)
        margin = float(plan.parameters.margin_threshold_mm)
        rows += _anatomical_rows(case, case_dir, out_dir, keywords.get("spacing_mm"), margin, record)
        record.update(status="done", rows=rows, summary=plan.summary())
        write_text(out_dir / STATUS_FILE, json.dumps(record, indent=1, default=str))
    except InvalidPlanError as exc:
        record.update(error=str(exc), kind="invalid")
    except LiverPlanError as exc:
        record.update(error=str(exc), kind="input")
    except Exception as exc:  # noqa: BLE001 - one broken case must not stop the cohort
        record.update(error=f"{type(exc).__name__}: {exc}", kind="error", traceback=traceback.format_exc())
    return record


def _finished(out_root: Path, name: str) -> dict | None:
    status = out_root / name / STATUS_FILE
    if not status.is_file():
        return None
    try:
        record = json.loads(status.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        return None
    return record if record.get("status") == "done" else None


def _run_local(todo, out_root, workers, options):
    if workers <= 1:
        for case_dir in todo:
            yield plan_case(case_dir, out_root, **options)
        return
    # "spawn": VTK and SimpleITK hold threads and OpenGL state that fork does not copy safely.
    with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
        futures = [pool.submit(plan_case, case_dir, out_root, **options) for case_dir in todo]
        for future in as_completed(futures):
            yield future.result()


def _run_dask(todo, out_root, scheduler, options):
    try:
        from distributed import Client
        from distributed import as_completed as dask_completed
    except ImportError:
        raise InputError("--scheduler needs dask distributed: pip install 'liverplan[cluster]'") from None
    try:
        client = Client(scheduler, timeout="20s")
    except (OSError, TimeoutError) as exc:
        raise InputError(f"cannot reach the Dask scheduler at {scheduler!r} ({exc})") from None
    try:
        futures = client.map(plan_case, [str(p) for p in todo], out_root=str(out_root), pure=False, **options)
        for future in dask_completed(futures):
            yield future.result()
    finally:
        client.close()


def run_batch(
    cases_dir,
    out_dir,
    *,
    workers: int = 1,
    scheduler: str | None = None,
    spacing_mm: float | None = None,
    progress: Callable[[float, str], None] | None = None,
    force: bool = False,
    margin_mm: float | None = None,
) -> dict[str, Any]:
    """Plan every case of a cohort folder; see the module documentation.

    ``force`` re-plans finished cases and overwrites output folders the batch did not
    write; ``margin_mm`` is the margin of PSR (threshold) and anatomical plans (10 mm).

    Returns
    -------
    dict: ``done``, ``skipped``, ``failed``, ``invalid`` (counts), ``failures`` (case and
    error of each failed case), ``cases`` (status per case), ``measurements`` (CSV path).
    """
    from ..cases.io import write_text
    from .study import write_table_csv

    if workers < 1:
        raise InputError(f"--workers must be at least 1, got {workers}")
    cases = find_cases(cases_dir)
    out_root = Path(out_dir)
    out_root.mkdir(parents=True, exist_ok=True)
    records: dict[str, dict] = {}
    todo = []
    for case_dir in cases:
        finished = None if force else _finished(out_root, case_dir.name)
        if finished is not None:
            records[case_dir.name] = dict(finished, skipped=True)
        else:
            todo.append(case_dir)
    options = {"spacing_mm": spacing_mm, "force": force, "margin_mm": margin_mm}
    runner = _run_dask(todo, out_root, scheduler, options) if scheduler else _run_local(todo, out_root, workers, options)
    for count, record in enumerate(runner, start=1):
        records[record["case"]] = record
        if record["status"] != "done":
            log.warning("case %s failed: %s", record["case"], record["error"])
        if progress is not None:
            progress(count / max(1, len(todo)), f"{record['case']} {record['status']}")
    rows = [row for name in sorted(records) for row in records[name].get("rows", [])]
    measurements = write_table_csv(rows, out_root / "measurements.csv") if rows else None
    failures = [{"case": r["case"], "error": r["error"], "kind": r["kind"]} for r in records.values() if r["status"] != "done"]
    summary = {
        "done": sum(1 for r in records.values() if r["status"] == "done" and not r.get("skipped")),
        "skipped": sum(1 for r in records.values() if r.get("skipped")),
        "failed": len(failures),
        "invalid": sum(1 for f in failures if f["kind"] == "invalid"),
        "failures": sorted(failures, key=lambda f: f["case"]),
        "cases": {name: records[name]["status"] for name in sorted(records)},
        "measurements": str(measurements) if measurements else None,
    }
    write_text(out_root / "batch-summary.json", json.dumps(summary, indent=1))
    return summary
