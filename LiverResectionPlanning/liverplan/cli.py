"""The ``liverplan`` command: plan, demo, info, reevaluate, study, batch.

This module is the command line's parser and entry (:func:`main`, the console script
:func:`run`): it parses the arguments, calls the command in
:data:`liverplan.commands.COMMANDS` and turns errors into messages and exit codes.

Exit codes: 0 ok, 2 usage, 3 bad input, 4 the plan is invalid (the surface does not
separate the liver, or cuts a tumour); their names are in :mod:`liverplan.commands`.
Messages say what to change. Progress goes to stderr (a bar on a terminal, plain lines
otherwise); ``--json`` prints the summary on stdout for scripts.
"""

from __future__ import annotations

import argparse
import csv
import errno
import logging
import os
import sys
from pathlib import Path

from . import __version__
from .commands import COMMANDS, EXIT_INPUT, EXIT_INVALID_PLAN, _vector
from .errors import InvalidPlanError, LiverPlanError

__all__ = ["main", "run", "build_parser"]


def _pair(text: str) -> tuple[int, int]:
    try:
        values = tuple(int(v) for v in text.lower().replace("x", ",").split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected N,M (or NxM), got {text!r}") from None
    if len(values) == 1:
        values = values * 2
    if len(values) != 2 or min(values) < 1:
        raise argparse.ArgumentTypeError(f"expected two positive integers, got {text!r}")
    return values


EPILOGS = {
    "plan": """examples:
  liverplan plan case-a --out plans/case-a
  liverplan plan case-a --out plans/case-a --pi=-40,-180,-300 --pe=-160,-180,-300
      (write --pi=X,Y,Z with "=" when X is negative)
  liverplan plan case-a --out plans/a-curve --curve drawn.mrk.json --surface bspline --n-control 6,6
  liverplan plan --liver liver.stl --tumour t1.stl --tumour t2.stl --out plans/x --json
  liverplan plan --liver liver.nii.gz --tumour tumours.nii.gz --out plans/y   (label files)
  liverplan plan lits-7 --labels lits --out plans/z    (segmentation-7.nii: 1 liver, 2 tumour)
  liverplan plan case-b --out plans/b --resection "sphere:pi=10,-20,30;pe=60,-20,30;tumours=1" \
      --resection "curve:drawn.mrk.json;tumours=2" --resection auto:tumours=3,4   (tumours from 1)
  liverplan plan case-b --out plans/b --plan-spec spec.json     # {"resections": [{"method": ...}, ...]}
  the case folder layouts and case.json: `liverplan info --help`""",
    "demo": """examples:
  liverplan demo                      # writes ./demo-output/
  liverplan demo --out /tmp/demo --force""",
    "info": """examples:
  liverplan info case-a
  liverplan info case-a --json
  liverplan info lits-17 --labels lits               # segmentation-17.nii: 1 liver, 2 tumour
  liverplan info case-b --manifest > case-b/case.json # save the inferred manifest, correct it, rerun

case folders (docs/user_guide.md, "Case folders"): TotalSegmentator output (liver.nii.gz,
liver_tumor.nii.gz, liver_vessels.nii.gz, liver_segment_1..8.nii.gz), MSD Task03 liver_N.nii.gz,
LiTS segmentation-N.nii, MSD Task08 hepaticvessel_N.nii.gz, 3D-IRCADb masks (liver,
livertumor01.., portalvein, venoussystem), a Slicer .seg.nrrd, a DICOM SEG .dcm, or files named
*liver*, *tumour*, *portal*, *hepatic*. A case.json in the folder names the files instead:
  {"frame": "LPS", "units": "mm", "files": [
    {"path": "liver.nii.gz", "role": "liver"},
    {"path": "lesions.nii.gz", "role": "tumour"},
    {"path": "labels.nii.gz", "role": "labels", "labels": {"liver": [1], "tumour": [2], "S5": [5]}}]}
roles: liver, tumour, portal, hepatic, vessels, segment (with "segment": 1..8), labels, cyst.""",
    "reevaluate": """examples (after editing the control points in plan.json):
  liverplan reevaluate plans/case-a/plan.json --case case-a --out plans/case-a-edited
  liverplan reevaluate plans/b/plan.json --case case-b --out plans/b2 --replace-resection 2 "sphere:pi=..;pe=.."
  liverplan reevaluate plans/b/plan.json --case case-b --out plans/b3 --control-point 2:1,2=10.5,-20,31""",
    "study": """examples:
  liverplan study measurements.csv --out study   # columns: case, method, tumour, metrics...""",
    "batch": """examples:
  liverplan batch cohort/ --out cohort-plans --workers 2
  liverplan batch cohort/ --out cohort-plans --scheduler tcp://127.0.0.1:8786
  liverplan batch cohort/ --out cohort-plans --force   # re-plan every case

each case folder (any layout that `liverplan info` reads) may hold:
  plan-parameters.json  keywords of the PSR plan, e.g.
      {"p_internal": [-40, -180, -300], "p_external": [-160, -180, -300], "surface": "bspline"}
  branches.json         portal branch points per segment (LPS mm): an anatomical plan "AR"
      {"S5": [[x, y, z], ...], "S6": [[x, y, z], ...], ...}
Couinaud segments in the case (liver_segment_N files, S1..S8 labels) give the plan "AR-Couinaud".
Anatomical plans remove every territory within --margin of a tumour. Finished cases are skipped;
a case folder in --out that the batch did not write is never overwritten without --force.
`liverplan study cohort-plans/measurements.csv` then compares PSR with each anatomical plan.""",
}


def _add_case_arguments(parser: argparse.ArgumentParser) -> None:
    files = "a mesh (.vtk .vtp .stl .ply .obj) or a label image (.nrrd .nii.gz .mha, non-zero voxels)"
    parser.add_argument("--liver", type=Path, help=f"liver file (instead of CASE_DIR): {files}; with --labels "
                        "a label image of several structures, a .seg.nrrd, or a DICOM SEG")
    parser.add_argument("--tumour", "--tumor", type=Path, action="append", default=[],
                        help=f"tumour file, {files}: each closed part, label value and connected blob is one tumour "
                        "(repeatable)")
    parser.add_argument("--portal", type=Path, help=f"portal vein file: {files}")
    parser.add_argument("--hepatic", type=Path, help=f"hepatic veins file: {files}")
    _add_labels_option(parser)
    parser.add_argument("--mesh-frame", choices=("lps", "ras"), default=None,
                        help="frame of the mesh files' coordinates (default: case.json's, else lps, as Slicer writes models)")


def _add_labels_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--labels", metavar="SPEC",
                        help="label values of the case's label image: liver=1,tumour=2 (ranges tumour=2-9, Couinaud "
                        "S1=1..; ignored=V leaves a value out), or task03 / lits (1 liver, 2 tumour), task08 (1 vessels, "
                        "2 tumour), couinaud (1-8)")


def _add_plan_options(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group("planning options")
    group.add_argument("--pi", type=_vector, help="internal reference point X,Y,Z (mm, LPS)")
    group.add_argument("--pe", type=_vector, help="external reference point X,Y,Z (mm, LPS)")
    group.add_argument("--line", type=Path, help="Slicer markups line (.mrk.json): internal then external point")
    group.add_argument("--curve", type=Path, help="closed curve control points (.mrk.json, or a text file of X Y Z rows)")
    group.add_argument("--placement", choices=("auto", "paper"), default="auto",
                       help="without points or curve: the smallest resection keeping --margin (auto, default) "
                       "or the paper's initial placement (paper)")
    group.add_argument("--contour-mode", choices=("cut", "band"), default="cut")
    group.add_argument("--band-thickness", type=float, help="band mode: contour thickness in mm")
    group.add_argument("--contour-points", type=int, default=100)
    group.add_argument("--power", type=float, default=0.9999, help="EFA power kept (default 0.9999)")
    group.add_argument("--grid", type=_pair, default=(50, 50), help="filled grid size N,M (default 50,50)")
    group.add_argument("--surface", choices=("bezier", "bspline", "nurbs"), default="bezier")
    group.add_argument("--degree", type=_pair, default=(3, 3))
    group.add_argument("--n-control", type=_pair, help="B-spline/NURBS control points N,M (default 6,6)")
    group.add_argument("--resolution", type=_pair, default=(200, 200), help="surface mesh samples (default 200,200)")
    group.add_argument("--spacing", type=float, help="voxel size in mm for volumetry (default: the case labelmap, else 1)")
    group.add_argument("--margin", type=float, default=10.0, help="safety margin threshold in mm (default 10)")
    group.add_argument("--no-report", action="store_true", help="skip report.html")
    group.add_argument("--no-render", action="store_true", help="report without 3D renders")


def _add_common_output(parser: argparse.ArgumentParser, *, out_default=None) -> None:
    parser.add_argument("--out", type=Path, default=out_default, required=out_default is None, help="output folder")
    parser.add_argument("--force", action="store_true", help="write into a non-empty output folder")


def _add_verbosity(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--quiet", action="store_true", help="no progress output")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON on stdout")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="liverplan",
        description="Parenchyma-sparing liver resection planning (contour, Bezier surface, volumetry, margins).",
    )
    parser.add_argument("--version", action="version", version=f"liverplan {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def command(name, help_text):
        return sub.add_parser(name, help=help_text, description=help_text, epilog=EPILOGS[name],
                              formatter_class=argparse.RawDescriptionHelpFormatter)

    plan = command("plan", "plan a resection of one case and write plan.json, meshes, masks and report.html")
    plan.add_argument("case_dir", nargs="?", type=Path, help="case folder (liver, tumour(s), portal, hepatic files)")
    _add_case_arguments(plan)
    _add_plan_options(plan)
    _add_resection_options(plan)
    _add_common_output(plan)
    _add_verbosity(plan)

    demo = command("demo", "plan the built-in ellipsoid phantom end to end")
    _add_common_output(demo, out_default=Path("demo-output"))
    demo.add_argument("--no-render", action="store_true", help="report without 3D renders")
    _add_verbosity(demo)

    info = command("info", "the files of a case (its manifest), mesh and voxel volumes, sanity checks")
    info.add_argument("case_dir", type=Path)
    _add_labels_option(info)
    info.add_argument("--spacing", type=float, help="voxel size in mm for the voxel volumes of a mesh case (default 1)")
    info.add_argument("--manifest", action="store_true", help="print only the inferred case.json manifest")
    info.add_argument("--json", action="store_true", help="print as JSON")

    reevaluate = command("reevaluate", "re-run mesh, volumetry and margins of a saved (edited) plan")
    reevaluate.add_argument("plan_file", type=Path)
    reevaluate.add_argument("--case", type=Path, required=True, help="the case folder the plan was made on")
    reevaluate.add_argument("--mesh-frame", choices=("lps", "ras"), default=None,
                            help="frame of the case's mesh files (default: case.json's, else lps)")
    reevaluate.add_argument("--no-report", action="store_true")
    reevaluate.add_argument("--no-render", action="store_true")
    _add_resection_edits(reevaluate)
    _add_common_output(reevaluate)
    _add_verbosity(reevaluate)

    study = command("study", "paired statistics (PSR vs AR) and box plots from a measurements table")
    study.add_argument("table", type=Path, help="CSV with columns case, method, [tumour], metrics")
    study.add_argument("--alpha", type=float, default=0.05)
    _add_common_output(study)
    study.add_argument("--json", action="store_true")

    batch = command("batch", "plan every case of a cohort folder (resumable, parallel)")
    batch.add_argument("cases_dir", type=Path, help="folder of case folders")
    batch.add_argument("--workers", type=int, default=1, help="worker processes (default 1)")
    batch.add_argument("--scheduler", help="Dask distributed scheduler address (runs the batch on that cluster)")
    batch.add_argument("--spacing", type=float, help="voxel size in mm (default: each case's labelmap, else 1)")
    batch.add_argument("--margin", type=float, help="margin in mm of PSR (threshold) and anatomical plans (default 10)")
    batch.add_argument("--out", type=Path, required=True, help="output folder (one folder per case)")
    batch.add_argument("--force", action="store_true",
                       help="re-plan finished cases and overwrite case folders in --out that the batch did not write")
    _add_verbosity(batch)
    return parser


def _add_resection_options(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group("several resections (docs/plan-format.md)")
    group.add_argument(
        "--resection", action="append", default=[], metavar="SPEC",
        help="a resection (repeatable): sphere:pi=X,Y,Z;pe=X,Y,Z[;tumours=1,2][;name=N], curve:FILE[;tumours=..], "
        "auto:tumours=1,2 (tumours numbered from 1, as liverplan info lists them)",
    )
    group.add_argument("--plan-spec", type=Path, help='JSON file {"resections": [{"method": "sphere", ...}, ...]}')


def _add_resection_edits(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group("edits to one resection")
    group.add_argument("--replace-resection", nargs=2, metavar=("N", "SPEC"),
                       help="re-plan resection N (from 1) from SPEC (the --resection syntax of plan)")
    group.add_argument("--control-point", action="append", default=[], metavar="N:I,J=X,Y,Z",
                       help="move control point (I, J) of resection N's surface to X,Y,Z (repeatable)")


def _usable_streams() -> None:
    """A closed stdout/stderr writes nowhere; a file name that is not UTF-8 prints escaped."""
    for name in ("stdout", "stderr"):
        stream = getattr(sys, name)
        if stream is None or getattr(stream, "closed", False):
            setattr(sys, name, open(os.devnull, "w", encoding="utf-8"))  # noqa: SIM115 (lives as long as the process)
        elif hasattr(stream, "reconfigure"):
            stream.reconfigure(errors="backslashreplace")


def _os_message(error: OSError) -> str:
    where = f" {error.filename}" if error.filename else ""
    hint = {
        errno.ENOSPC: "free disk space or choose another --out",
        errno.EFBIG: "the file system refused a file this large (file size limit); choose another --out",
        errno.EDQUOT: "the disk quota is exhausted; free space or choose another --out",
        errno.EACCES: "check the permissions, or choose another --out",
        errno.EROFS: "the file system is read-only; choose another --out",
        errno.ENAMETOOLONG: "choose a shorter name",
    }.get(error.errno, "check the path and the disk")
    return f"cannot read or write{where}: {error.strerror or error}; {hint}"


def main(argv=None) -> int:
    _usable_streams()
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exit_:
        return int(exit_.code or 0)
    try:
        return COMMANDS[args.command](args)
    except InvalidPlanError as error:
        print(f"liverplan {args.command}: the plan is invalid: {error}", file=sys.stderr)
        return EXIT_INVALID_PLAN
    except LiverPlanError as error:
        print(f"liverplan {args.command}: {error}", file=sys.stderr)
        return EXIT_INPUT
    except OSError as error:
        print(f"liverplan {args.command}: {_os_message(error)}", file=sys.stderr)
        return EXIT_INPUT
    except UnicodeError as error:
        where = getattr(args, "table", None) or "a file"
        print(f"liverplan {args.command}: {where} is not UTF-8 text ({error.reason}); give a text file "
              "(CSV, JSON, markups) saved as UTF-8", file=sys.stderr)
        return EXIT_INPUT
    except csv.Error as error:
        print(f"liverplan {args.command}: the table is not a CSV text file ({error}); give a UTF-8 CSV file",
              file=sys.stderr)
        return EXIT_INPUT
    except MemoryError:
        print(f"liverplan {args.command}: out of memory: choose a larger --spacing or a smaller --resolution/--grid",
              file=sys.stderr)
        return EXIT_INPUT


#: Commands whose process ends as soon as they are done (:func:`run`).
QUICK_EXIT_COMMANDS = ("plan", "demo", "info", "reevaluate")


def run() -> None:
    """The ``liverplan`` console script: :func:`main`, then the end of the process.

    After a plan the interpreter would spend about half a second destroying VTK objects,
    images and distance structures one by one; every output file is closed by then, so the
    process of a single-case command ends at once, streams flushed. ``batch`` and ``study``
    end normally (a batch may have worker processes to shut down).
    """
    code = main()
    if len(sys.argv) > 1 and sys.argv[1] in QUICK_EXIT_COMMANDS:
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):
                pass
        logging.shutdown()
        os._exit(code)
    raise SystemExit(code)


if __name__ == "__main__":
    run()
