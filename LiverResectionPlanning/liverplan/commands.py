"""The commands of the ``liverplan`` command line: what plan, demo, info, reevaluate, study and
batch do with their parsed arguments, and the exit code each returns.

:mod:`liverplan.cli` parses the arguments, calls the command's entry of :data:`COMMANDS`
and turns errors into messages; this module imports nothing of the command line itself.
Exit codes: 0 ok, 2 usage, 3 bad input, 4 the plan is invalid (the surface does not
separate the liver, or cuts a tumour).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from .errors import InputError, TumourCutError

__all__ = ["COMMANDS", "ProgressPrinter", "DEMO_TUMOURS", "EXIT_OK", "EXIT_USAGE", "EXIT_INPUT", "EXIT_INVALID_PLAN"]

EXIT_OK, EXIT_USAGE, EXIT_INPUT, EXIT_INVALID_PLAN = 0, 2, 3, 4

#: The demo's tumour: ((x, y, z), radius) in mm, placed so that the automatic reference
#: points (METHOD.md 1a: the cut passes halfway between tumour and liver centre) leave a
#: margin of about 12 mm.
DEMO_TUMOURS = (((50.0, -15.0, 10.0), 12.0),)


class ProgressPrinter:
    """progress(fraction, message) for the terminal: a bar on a TTY, lines otherwise."""

    def __init__(self, *, quiet: bool = False, stream=None, label: str = "") -> None:
        self.quiet = quiet
        self.stream = stream or sys.stderr
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.label = f"{label}: " if label else ""
        self.start = time.perf_counter()

    def __call__(self, fraction: float, message: str) -> None:
        if self.quiet:
            return
        elapsed = time.perf_counter() - self.start
        if self.tty:
            filled = int(round(30 * fraction))
            end = "\n" if fraction >= 1.0 else ""
            self.stream.write(f"\r{self.label}[{'#' * filled}{'.' * (30 - filled)}] {fraction:4.0%} {message:<20} {elapsed:5.1f} s{end}")
        else:
            self.stream.write(f"{self.label}{fraction:4.0%} {message} ({elapsed:.1f} s)\n")
        self.stream.flush()


def _vector(text: str) -> np.ndarray:
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X,Y,Z numbers, got {text!r}") from None
    if len(values) != 3 or not np.all(np.isfinite(values)):
        raise argparse.ArgumentTypeError(f"expected three finite numbers X,Y,Z, got {text!r}")
    from .kernels.validation import MAX_COORDINATE_MM

    if np.max(np.abs(values)) > MAX_COORDINATE_MM:
        raise argparse.ArgumentTypeError(f"coordinates beyond {MAX_COORDINATE_MM:g} mm in {text!r}: check the units")
    return np.array(values)


def _load_case(args):
    from .cases.layouts import read_case, read_case_files

    if getattr(args, "case_dir", None) is not None and args.liver is not None:
        raise InputError("give either CASE_DIR or --liver/--tumour files, not both")
    if getattr(args, "case_dir", None) is not None:
        case = read_case(args.case_dir, labels=args.labels, frame=args.mesh_frame)
    elif args.liver is not None:
        case = read_case_files(liver=args.liver, tumours=args.tumour, portal=args.portal, hepatic=args.hepatic,
                               labels=args.labels, frame=args.mesh_frame)
    else:
        raise InputError("no case given: pass CASE_DIR or --liver (and --tumour) files")
    return case


def _plan_keywords(args) -> dict:
    from .cases.io import read_markups
    from .kernels.validation import check_plan_sizes

    check_plan_sizes(grid=args.grid, mesh_resolution=args.resolution, contour_points=args.contour_points,
                     n_control=args.n_control)

    keywords = dict(
        contour_mode=args.contour_mode, band_thickness_mm=args.band_thickness, contour_points=args.contour_points,
        power=args.power, grid=args.grid, surface=args.surface, degree=args.degree, n_control=args.n_control,
        mesh_resolution=args.resolution, spacing_mm=args.spacing, margin_threshold_mm=args.margin,
        placement=getattr(args, "placement", "auto"),
    )
    if (args.pi is None) != (args.pe is None):
        raise InputError("give both --pi and --pe, or neither (automatic placement)")
    chosen = [name for name, value in (("--pi/--pe", args.pi), ("--line", args.line), ("--curve", args.curve)) if value is not None]
    if len(chosen) > 1:
        raise InputError(f"choose one of {', '.join(chosen)}")
    if args.pi is not None:
        keywords.update(p_internal=args.pi, p_external=args.pe)
    elif args.line is not None:
        points = read_markups(args.line)
        if len(points) != 2:
            raise InputError(f"{args.line}: a line needs exactly 2 points (internal, external), found {len(points)}")
        keywords.update(p_internal=points[0], p_external=points[1])
    elif args.curve is not None:
        keywords.update(method="curve", control_points=read_markups(args.curve))
    return keywords


def _with_resections(args, keywords: dict) -> dict:
    """The plan_resection keywords with the --resection / --plan-spec resections."""
    from .cases.io import read_markups
    from .planning.resections import parse_resection, read_plan_spec

    specs = [parse_resection(text, read_curve=read_markups) for text in args.resection]
    if args.plan_spec is not None:
        specs += read_plan_spec(args.plan_spec)
    if not specs:
        return keywords
    single = [name for name in ("pi", "line", "curve") if getattr(args, name) is not None]
    if single:
        raise InputError(f"--{single[0]} describes one resection: with --resection/--plan-spec, give it as a --resection")
    return dict(keywords, resections=specs)


def _edited(plan, case, args):
    """The plan with the command line's edits of one resection applied."""
    from .cases.io import read_markups
    from .planning.planner import plan_resection
    from .planning.resections import parse_resection

    for text in args.control_point:
        head, _, point = text.partition("=")
        number, _, ij = head.partition(":")
        try:
            index = int(number) - 1
            i, j = (int(v) for v in ij.split(","))
            position = _vector(point)
        except (ValueError, argparse.ArgumentTypeError):
            raise InputError(f"--control-point {text!r}: expected N:I,J=X,Y,Z (resection N from 1)") from None
        if not 0 <= index < len(plan.resections):
            raise InputError(f"--control-point: the plan has {len(plan.resections)} resection(s), no resection {number}")
        net = plan.resections[index].surface.control_points.shape
        if not (0 <= i < net[0] and 0 <= j < net[1]):
            raise InputError(f"--control-point: resection {number}'s control net is {net[0]} x {net[1]}, no ({i}, {j})")
        plan = plan.with_control_point(i, j, position, resection=index)
    if args.replace_resection:
        number, text = args.replace_resection
        if not number.isdigit() or not 1 <= int(number) <= len(plan.resections):
            raise InputError(f"--replace-resection: N must be 1 to {len(plan.resections)}, got {number!r}")
        old = plan.resections[int(number) - 1]
        spec = dict(parse_resection(text, read_curve=read_markups), name=old.name)
        spec.setdefault("tumours", old.tumours)
        if spec["tumours"] is None:
            spec.pop("tumours")
        new = plan_resection(case, resections=[spec], evaluate=False, **_parameters_of(old))
        plan = plan.with_resection(int(number) - 1, new.resections[0])
    return plan


def _parameters_of(resection) -> dict:
    """plan_resection keywords that repeat a resection's parameters (its method aside)."""
    keywords = resection.parameters.to_dict()
    keywords.pop("method")
    return keywords


def _finish(plan, case, args, *, report: bool, render: bool) -> dict:
    from .outputs.folders import prepare_output_folder, write_plan_outputs

    plan.check_valid()
    volumetry = getattr(plan, "volumetry", None)
    if volumetry is not None and getattr(volumetry, "cuts_tumour", False):
        # The volumetry can see a cut between two tumour voxels that the margins miss.
        raise TumourCutError(volumetry.warnings[0] if volumetry.warnings else "the surface passes through a tumour")
    folder = prepare_output_folder(args.out, force=args.force)
    written = write_plan_outputs(plan, case, folder, report=report, render=render)
    summary = plan.summary()
    summary["outputs"] = {name: str(path) for name, path in written.items()}
    return summary


def _print_summary(summary: dict, args) -> None:
    if args.json:
        print(json.dumps(summary, indent=1))
        return
    if args.quiet:
        return
    volumes = summary.get("volumes") or {}
    lines = [f"case {summary['case']}: {summary['method']} plan, {summary['surface']} surface"]
    if volumes:
        lines.append(
            f"  resected {volumes['resected_ml']:.1f} ml, remnant {volumes['remnant_ml']:.1f} ml "
            f"of {volumes['total_ml']:.1f} ml ({volumes['remnant_percent']:.1f} % remnant)"
        )
    for index, margin in enumerate(summary.get("margins", [])):
        state = "CUTS THE TUMOUR" if margin.get("cuts_tumour") else f"{margin['min_mm']:.1f} mm"
        lines.append(f"  tumour {index + 1}: margin {state}")
    for entry in summary.get("resections", []) if len(summary.get("resections", [])) > 1 else []:
        tumours = ", ".join(str(t) for t in entry.get("tumours_removed", [])) or "none"  # numbered from 1
        lines.append(f"  {entry['name']}: resected {entry.get('resected_ml', float('nan')):.1f} ml, tumour(s) {tumours}")
    if len(summary.get("resections", [])) > 1 and volumes:
        lines.append(f"  overlap between resections {volumes.get('overlap_ml', 0.0):.1f} ml (counted once)")
    for warning in summary.get("warnings", []):
        lines.append(f"  warning: {warning}")
    if "outputs" in summary:
        lines.append(f"  written to {Path(next(iter(summary['outputs'].values()))).parent}")
    print("\n".join(lines))


def _run_plan(args) -> int:
    from .planning.planner import plan_resection

    _check_out(args)
    case = _load_case(args)
    keywords = _with_resections(args, _plan_keywords(args))
    plan = plan_resection(case, progress=ProgressPrinter(quiet=args.quiet, label=case.name), **keywords)
    _print_summary(_finish(plan, case, args, report=not args.no_report, render=not args.no_render), args)
    return EXIT_OK


def _run_demo(args) -> int:
    from .cases.phantom import ellipsoid_case
    from .planning.planner import plan_resection

    case = ellipsoid_case(tumours=DEMO_TUMOURS, name="demo-phantom")
    plan = plan_resection(case, progress=ProgressPrinter(quiet=args.quiet, label="demo"))
    _print_summary(_finish(plan, case, args, report=True, render=not args.no_render), args)
    return EXIT_OK


def _run_info(args) -> int:
    from .cases.casefiles import case_from_manifest
    from .cases.io import case_info
    from .cases.layouts import infer_manifest

    if args.manifest:
        # A draft even for an ambiguous folder: the user corrects it and saves it as case.json.
        print(infer_manifest(args.case_dir, labels=args.labels, strict=False).to_json())
        try:
            infer_manifest(args.case_dir, labels=args.labels)
        except InputError as error:
            print(f"liverplan info: this draft needs correcting before use: {error}", file=sys.stderr)
            return EXIT_INPUT
        return EXIT_OK
    manifest = infer_manifest(args.case_dir, labels=args.labels)
    case = case_from_manifest(manifest, name=Path(args.case_dir).name)
    info = case_info(case, voxel_spacing_mm=args.spacing)
    info["manifest"] = manifest.to_dict()
    if args.json:
        print(json.dumps(info, indent=1))
    else:
        print(f"case {info['name']} ({manifest.layout} layout; `--manifest` prints it as case.json)")
        for entry in manifest.files:
            print(f"  file {entry.path}: {entry.role}" + (f" {dict(entry.labels)}" if entry.labels else "")
                  + (f" S{entry.segment}" if entry.segment else ""))
        for ignored in manifest.ignored:
            print(f"  ignored {ignored}")
        print(f"  {'structure':<10} {'mesh volume':>12} {'voxel volume':>13}  (voxels: {info['voxels_from']}, "
              f"{' x '.join(f'{s:g}' for s in info['voxel_spacing_mm'])} mm)")
        for row in info["structures"]:
            closed = "closed" if row["closed"] else "NOT CLOSED"
            voxels = "" if row["voxel_volume_ml"] is None else f"{row['voxel_volume_ml']:9.1f} ml"
            print(f"  {row['structure']:<10} {row['mesh_volume_ml']:9.1f} ml {voxels:>13}  {row['triangles']:7d} "
                  f"triangles  {closed}")
        for segment, volume in (info["couinaud_segments_ml"] or {}).items():
            print(f"  Couinaud {segment:<4} {'':>11} {volume:9.1f} ml")
        for warning in info.get("warnings", []):
            print(f"  repaired or doubtful: {warning}")
        for problem in info["problems"]:
            print(f"  problem: {problem}")
    return EXIT_OK if not info["problems"] else EXIT_INPUT


def _run_reevaluate(args) -> int:
    from .cases.layouts import read_case
    from .planning.plan import ResectionPlan

    _check_out(args)
    plan = ResectionPlan.from_json(args.plan_file)
    from .kernels.validation import check_plan_sizes

    check_plan_sizes(grid=plan.parameters.grid, mesh_resolution=plan.parameters.mesh_resolution,
                     contour_points=plan.parameters.contour_points, n_control=plan.parameters.n_control)
    case = read_case(args.case, frame=args.mesh_frame)
    plan = _edited(plan, case, args)
    plan = plan.reevaluate(case, progress=ProgressPrinter(quiet=args.quiet, label=case.name))
    _print_summary(_finish(plan, case, args, report=not args.no_report, render=not args.no_render), args)
    return EXIT_OK


def _run_study(args) -> int:
    from dataclasses import asdict

    from .cohort.study import (
        box_plots,
        compare,
        read_table,
        results_table_markdown,
        write_results_csv,
        write_results_markdown,
    )
    from .outputs.folders import prepare_output_folder

    rows = read_table(args.table)
    methods = {str(row.get("method") or "").strip() for row in rows} - {""}
    if len(methods) > 2 and "PSR" in methods:
        # A batch cohort: PSR against each anatomical plan (AR, AR-Couinaud), one folder each.
        from .cohort.study import compare_with

        pairs = {f"{other}_vs_PSR": found for other, found in compare_with(rows, "PSR", alpha=args.alpha).items()}
    else:
        pairs = {"": compare(rows, alpha=args.alpha)}
    folder = prepare_output_folder(args.out, force=args.force)
    written, document = [], {}
    for sub, comparisons in pairs.items():
        where = folder / sub
        where.mkdir(exist_ok=True)
        written += [write_results_markdown(comparisons, where / "results.md"), write_results_csv(comparisons, where / "results.csv")]
        written += box_plots(rows, where, comparisons=comparisons, methods=comparisons[0].methods)
        document[sub] = comparisons
    if args.json:
        from .planning.planfile import json_types

        found = {sub: [json_types(asdict(c)) for c in comparisons] for sub, comparisons in document.items()}
        print(json.dumps({"comparisons": found.get("", found), "outputs": [str(p) for p in written]}, indent=1))
    else:
        for sub, comparisons in document.items():
            print((f"{sub}:\n" if sub else "") + results_table_markdown(comparisons))
        print(f"written to {folder}")
    return EXIT_OK


def _run_batch(args) -> int:
    from .cohort.batch import run_batch

    summary = run_batch(
        args.cases_dir, args.out, workers=args.workers, scheduler=args.scheduler, spacing_mm=args.spacing,
        progress=ProgressPrinter(quiet=args.quiet, label="batch"), force=args.force, margin_mm=args.margin,
    )
    if args.json:
        print(json.dumps(summary, indent=1))
    elif not args.quiet:
        print(f"{summary['done']} planned, {summary['skipped']} already done, {summary['failed']} failed")
        for failure in summary["failures"]:
            print(f"  {failure['case']}: {failure['error']}")
    return EXIT_OK if summary["failed"] == 0 else EXIT_INVALID_PLAN if summary["invalid"] else EXIT_INPUT


COMMANDS = {
    "plan": _run_plan,
    "demo": _run_demo,
    "info": _run_info,
    "reevaluate": _run_reevaluate,
    "study": _run_study,
    "batch": _run_batch,
}


def _check_out(args) -> None:
    """Refuse an unusable --out before the (long) computation, not after it."""
    from .outputs.folders import check_output_folder

    check_output_folder(args.out, force=args.force)
