"""End to end: ``liverplan plan`` in a fresh process, with its report and renders.

Two cases: liver-case-a (five meshes) and a label-image case of 512 x 512 x 300 voxels
(0.75 x 0.75 x 1 mm, a CT's grid) made from liver-case-a's meshes in the 3D-IRCADb layout
(``liver.nrrd``, ``livertumor01.nrrd``, ``portalvein.nrrd``, ``venoussystem.nrrd``), built
once into a temporary folder. Each run is a new ``python -m liverplan.cli plan CASE --out
DIR --json`` process timed from outside (start-up, imports, reading, planning, writing,
report). The shares of the stages come from a second process that runs the same steps as
the command with a clock around each (:data:`_STAGES_SCRIPT`).

A baseline tree (``--baseline DIR``: a ``LiverResectionPlanning`` folder, e.g. from
``git archive d007f09 LiverResectionPlanning | tar -x -C DIR``) runs the same way in the
same run, interleaved, so that ratios compare code, not machine load::

    python benchmarks/bench_cli.py --baseline /tmp/base/LiverResectionPlanning --repeat 3

``python benchmarks/run.py --filter bench_cli`` times the current tree only (one run each).
Targets (issue 14, item 6): at most 3 s on liver-case-a, at most 8 s on the label case.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
TREE = HERE.parent / "LiverResectionPlanning"
LABEL_SHAPE = (512, 512, 300)  # x, y, z voxels
LABEL_SPACING_MM = (0.75, 0.75, 1.0)

# The steps of ``liverplan plan CASE --out DIR`` (commands._run_plan), each timed; printed as JSON.
# A baseline tree older than liverplan.commands has the same functions in liverplan.cli.
_STAGES_SCRIPT = r"""
import json, sys, time
start = time.perf_counter()
import liverplan.cli as cli
try:
    import liverplan.commands as commands
except ImportError:
    commands = cli
times = {"imports": time.perf_counter() - start}
args = cli.build_parser().parse_args(["plan", sys.argv[1], "--out", sys.argv[2], "--quiet", "--force"])
clock = time.perf_counter()
case = commands._load_case(args)
times["read case"] = time.perf_counter() - clock
from liverplan import plan_resection  # the package's name in every tree compared
clock = time.perf_counter()
plan = plan_resection(case, **commands._with_resections(args, commands._plan_keywords(args)))
times["plan"] = time.perf_counter() - clock
times["plan stages"] = {k: v for k, v in plan.timings.items()}
from liverplan import report
original = report.write_report
def timed_report(*a, **k):
    clock = time.perf_counter()
    try:
        return original(*a, **k)
    finally:
        times["report"] = time.perf_counter() - clock
report.write_report = timed_report
clock = time.perf_counter()
commands._finish(plan, case, args, report=True, render=True)
times["outputs"] = time.perf_counter() - clock - times.get("report", 0.0)
times["total in process"] = time.perf_counter() - start
print("STAGES " + json.dumps(times))
"""


def _case_a_dir() -> Path | None:
    folder = Path(os.environ.get("LIVERPLAN_DATA", HERE.parents[1] / "shared" / "data"))
    case_dir = folder / "liver-case-a"
    return case_dir if (case_dir / "liver.vtk").is_file() else None


def build_label_case(folder, *, shape=LABEL_SHAPE, spacing_mm=LABEL_SPACING_MM) -> Path:
    """liver-case-a voxelised on a CT-like grid, one mask per structure (3D-IRCADb names).

    The grid is centred on the liver; the liver mask holds the tumours too (as 3D-IRCADb's
    does). Returns the case folder.
    """
    import numpy as np
    import SimpleITK as sitk

    from liverplan import geometry, io, layouts

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    case = layouts.read_case(_case_a_dir())
    bounds = np.reshape(case.liver.GetBounds(), (3, 2))
    centre = bounds.mean(axis=1)
    reference = sitk.Image([int(s) for s in shape], sitk.sitkUInt8)
    reference.SetSpacing([float(s) for s in spacing_mm])
    reference.SetOrigin([float(v) for v in centre - 0.5 * (np.asarray(shape) - 1) * np.asarray(spacing_mm)])
    structures = {"liver": case.liver, "portalvein": case.vessels.get("portal"), "venoussystem": case.vessels.get("hepatic")}
    structures.update({f"livertumor{i + 1:02d}": t for i, t in enumerate(case.tumours)})
    liver = None
    for name, mesh in structures.items():
        if mesh is None:
            continue
        mask = geometry.label_from_surface(mesh, reference)
        if name == "liver":
            liver = mask
        elif name.startswith("livertumor"):
            liver = sitk.Or(liver, mask)
        if not name == "liver":
            io.write_image(mask, folder / f"{name}.nrrd")
    io.write_image(liver, folder / "liver.nrrd")
    return folder


def run_cli(case_dir, out_dir, *, tree=TREE, extra=()) -> tuple[float, dict]:
    """Wall time (s) of one ``liverplan plan`` process and its --json summary (with the
    process's CPU time, user + system, under ``"cpu_s"``)."""
    import resource

    environment = dict(os.environ, PYTHONPATH=str(tree), VTK_SMP_BACKEND_IN_USE="STDThread")
    command = [sys.executable, "-m", "liverplan.cli", "plan", str(case_dir), "--out", str(out_dir), "--json", "--force",
               *extra]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    result = subprocess.run(command, capture_output=True, text=True, env=environment, check=False)
    elapsed = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if result.returncode != 0:
        raise RuntimeError(f"liverplan plan {case_dir} failed ({result.returncode}): {result.stderr[-2000:]}")
    summary = json.loads(result.stdout)
    summary["cpu_s"] = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return elapsed, summary


def run_stages(case_dir, out_dir, *, tree=TREE) -> dict:
    """Seconds per step of the command (imports, read case, plan, outputs, report) in one new process."""
    environment = dict(os.environ, PYTHONPATH=str(tree), VTK_SMP_BACKEND_IN_USE="STDThread")
    result = subprocess.run([sys.executable, "-c", _STAGES_SCRIPT, str(case_dir), str(out_dir)], capture_output=True,
                            text=True, env=environment, check=False)
    for line in result.stdout.splitlines():
        if line.startswith("STAGES "):
            return json.loads(line[7:])
    raise RuntimeError(f"stage timing of {case_dir} failed: {result.stderr[-2000:]}")


def _cases(work: Path) -> list[tuple[str, Path]]:
    case_a = _case_a_dir()
    if case_a is None:
        return []
    label_dir = work / "label-case-512x512x300"
    if not (label_dir / "liver.nrrd").is_file():
        build_label_case(label_dir)
    return [("liver-case-a", case_a), ("label case 512x512x300", label_dir)]


_WORK = Path(tempfile.gettempdir()) / "liverplan-bench-cli"


def stages():
    """run.py stages: one CLI process per call (run.py repeats them)."""
    result = []
    for name, case_dir in _cases(_WORK):
        out = _WORK / f"out-{case_dir.name}"
        result.append((f"liverplan plan {name}, new process, report and renders",
                       lambda case_dir=case_dir, out=out: run_cli(case_dir, out)))
    return result


def _row(name: str, now: float, before: float | None) -> str:
    if before is None:
        return f"| {name} | {now:.2f} | | |"
    return f"| {name} | {before:.2f} | {now:.2f} | {before / now if now else float('nan'):.2f}x |"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--baseline", type=Path, help="a LiverResectionPlanning folder of the code to compare with")
    parser.add_argument("--repeat", type=int, default=3, help="CLI runs per case and tree (median; default 3)")
    parser.add_argument("--work", type=Path, default=_WORK, help="folder for the label case and the outputs")
    args = parser.parse_args(argv)
    trees = {"now": TREE} | ({"before": args.baseline} if args.baseline else {})
    cases = _cases(args.work)
    if not cases:
        print("liver-case-a not found (set LIVERPLAN_DATA)", file=sys.stderr)
        return 1
    for name, case_dir in cases:
        walls, cpus, shares = {}, {}, {}
        for label, tree in trees.items():
            out = args.work / f"out-{label}-{case_dir.name}"
            run_cli(case_dir, out, tree=tree)  # warm-up: file cache, OpenGL probe cache
        runs: dict[str, list[dict]] = {}
        for _ in range(args.repeat):
            # Interleaved, so that a change of load strikes both trees alike.
            for label, tree in trees.items():
                wall, summary = run_cli(case_dir, args.work / f"out-{label}-{case_dir.name}", tree=tree)
                walls.setdefault(label, []).append(wall)
                cpus.setdefault(label, []).append(summary["cpu_s"])
                runs.setdefault(label, []).append(run_stages(case_dir, args.work / f"stages-{label}-{case_dir.name}",
                                                             tree=tree))
        for label, found in runs.items():
            # Median of each stage over the runs.
            shares[label] = {k: statistics.median(r[k] for r in found) for k in found[0] if k != "plan stages"}
            shares[label]["plan stages"] = {k: statistics.median(r["plan stages"].get(k, 0.0) for r in found)
                                            for k in found[0]["plan stages"]}
        before = statistics.median(walls["before"]) if "before" in walls else None
        print(f"\n{name}: median of {args.repeat} runs (s); `before` is {args.baseline}")
        print("walls (s): " + "; ".join(f"{k} {', '.join(f'{w:.2f}' for w in v)}" for k, v in walls.items()))
        print("load average at the end: " + ", ".join(f"{v:.1f}" for v in os.getloadavg()))
        print("| stage | before (s) | now (s) | speed-up |\n|---|---:|---:|---:|")
        print(_row("**liverplan plan, new process (wall)**", statistics.median(walls["now"]), before))
        print(_row("liverplan plan, new process (CPU, user + system)", statistics.median(cpus["now"]),
                   statistics.median(cpus["before"]) if "before" in cpus else None))
        for stage in ("imports", "read case", "plan", "outputs", "report", "total in process"):
            print(_row(stage, shares["now"].get(stage, 0.0), shares.get("before", {}).get(stage)))
        stages_now = shares["now"]["plan stages"]
        stages_before = shares.get("before", {}).get("plan stages", {})
        for stage, seconds in stages_now.items():
            print(_row(f"plan: {stage}", seconds, stages_before.get(stage)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
