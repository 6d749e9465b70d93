"""The hostile-input corpus, part 2: size options, output folders and the command line's
own failures (see test_hostile.py for the kinds of bad input files)."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

from liverplan.commands import EXIT_INPUT, EXIT_OK, EXIT_USAGE

from .test_hostile import (
    FAST,
    PHANTOM_PIPE,
    assert_clean_failure,
    assert_same_numbers,
    clean_phantom,
    plan_json,
    run,
)


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    return clean_phantom(tmp_path_factory.mktemp("clean"))



PARAMETER_KINDS = {
    "--grid 5000,5000": (("--grid", "5000,5000"), EXIT_INPUT, "--grid"),
    "--resolution 20000,20000": (("--resolution", "20000,20000"), EXIT_INPUT, "--resolution"),
    "--spacing 0.05": (("--spacing", "0.05"), EXIT_INPUT, "--spacing"),
    "--spacing 0": (("--spacing", "0"), EXIT_INPUT, "spacing"),
    "--contour-points 100000000": (("--contour-points", "100000000"), EXIT_INPUT, "--contour-points"),
    "--contour-points 1e8": (("--contour-points", "1e8"), EXIT_USAGE, "invalid int value"),
    "--n-control 3000,3000": (("--surface", "bspline", "--n-control", "3000,3000"), EXIT_INPUT, "--n-control"),
    "--pi 1e300": (("--pi=1e300,0,0", "--pe=229.9,-15,10"), EXIT_USAGE, "beyond"),
}


@pytest.mark.parametrize("kind", PARAMETER_KINDS)
def test_size_parameters_are_bounded_by_memory(tmp_path, clean, kind):
    source, _ = clean
    options, code, message = PARAMETER_KINDS[kind]
    pipe = () if any(o.startswith("--pi") for o in options) else PHANTOM_PIPE
    result = run("plan", source, *pipe, "--no-render", "--no-report", *options, "--out", tmp_path / "out")
    assert_clean_failure(result, code, message)
    assert not (tmp_path / "out").exists()


def test_curve_with_huge_coordinates(tmp_path, clean):
    source, _ = clean
    curve = tmp_path / "curve.txt"
    curve.write_text("1e300 0 0\n0 1e300 0\n0 0 1e300\n-1e300 0 0\n")
    result = run("plan", source, "--curve", curve, *FAST, "--out", tmp_path / "out")
    assert_clean_failure(result, EXIT_INPUT, "beyond")


# ------------------------------------------------------------------ kind 5: atomic, consistent outputs

@pytest.fixture(scope="module")
def done(tmp_path_factory, clean):
    """An output folder of a complete earlier run (with its report)."""
    source, _ = clean
    out = tmp_path_factory.mktemp("done") / "out"
    result = run("plan", source, *PHANTOM_PIPE, "--spacing", "2", "--no-render", "--out", out, "--quiet")
    assert result.returncode == EXIT_OK, result.stderr
    return out


def snapshot(folder: Path) -> dict:
    return {p.name: p.read_bytes() for p in folder.iterdir()}


@pytest.mark.slow
def test_full_disk_leaves_the_earlier_outputs_intact(tmp_path, clean, done):
    source, _ = clean
    out = tmp_path / "out"
    shutil.copytree(done, out)
    before = snapshot(out)
    # The file size limit makes every write past 64 kB fail with EFBIG, as a full disk does.
    result = run("plan", source, *PHANTOM_PIPE, *FAST, "--out", out, "--force", limit_file_bytes=64_000)
    assert_clean_failure(result, EXIT_INPUT, "choose another --out")
    assert snapshot(out) == before
    assert not [p for p in out.iterdir() if p.name.startswith(".liverplan-staging")]


@pytest.mark.slow
def test_force_removes_stale_outputs_and_keeps_foreign_files(tmp_path, clean, done):
    source, _ = clean
    out = tmp_path / "out"
    shutil.copytree(done, out)
    (out / "notes.txt").write_text("mine")
    assert (out / "report.html").exists()
    result = run("plan", source, *PHANTOM_PIPE, *FAST, "--out", out, "--force", "--quiet")
    assert result.returncode == EXIT_OK, result.stderr
    assert not (out / "report.html").exists()  # --no-report: the old report would describe another plan
    assert (out / "notes.txt").read_text(encoding="utf-8") == "mine"
    names = {p.name for p in out.iterdir() if not p.name.startswith(".")}
    assert names == {"plan.json", "resection_surface.vtp", "contour.vtp", "resected.nrrd", "remnant.nrrd", "notes.txt"}


def test_unusable_output_folders_are_refused_before_planning(tmp_path, clean):
    source, _ = clean
    regular = tmp_path / "file"
    regular.write_text("x")
    cases = {"below a regular file": (regular / "out", "is a file"),
             "300-character name": (tmp_path / ("x" * 300), "too long")}
    if Path("/sys").is_dir() and not os.access("/sys", os.W_OK) or os.geteuid() == 0:
        cases["read-only folder"] = (Path("/sys/liverplan-out"), "not writable")
    else:
        locked = tmp_path / "locked"
        locked.mkdir(mode=0o555)
        cases["read-only folder"] = (locked / "out", "not writable")
    for out, message in cases.values():
        assert_clean_failure(run("plan", source, *FAST, "--out", out), EXIT_INPUT, message)


# ------------------------------------------------------------------ kind 7: no traceback reaches a user

def test_binary_study_table(tmp_path):
    table = tmp_path / "study.csv"
    table.write_bytes(bytes(range(256)) * 8)
    assert_clean_failure(run("study", table, "--out", tmp_path / "out"), EXIT_INPUT, "UTF-8")


@pytest.mark.slow
def test_non_utf8_file_and_folder_names(tmp_path, clean):
    source, baseline = clean
    folder = Path(os.fsdecode(bytes(tmp_path) + b"/caf\xe9-case"))
    shutil.copytree(source, folder)
    os.rename(folder / "tumour.vtk", folder / os.fsdecode(b"tumour-\xe9.vtk"))
    out = Path(os.fsdecode(bytes(tmp_path) + b"/out-\xe9"))
    summary = plan_json(run("plan", folder, *PHANTOM_PIPE, *FAST, "--out", out, "--json", "--quiet"))
    assert_same_numbers(summary, baseline)
    assert (out / "resected.nrrd").is_file()


def test_closed_stderr_and_stdout(tmp_path, clean):
    source, _ = clean
    result = run("info", tmp_path / "missing", shell_suffix="2>&-")
    assert result.returncode == EXIT_INPUT
    result = run("info", source, "--json", shell_suffix=">&-")
    assert result.returncode == EXIT_OK, result.stderr
    assert "Traceback" not in result.stderr


def test_a_plan_the_volumetry_finds_invalid_is_never_written(tmp_path):
    """The volumetry can see a cut between two tumour voxels that the margins miss: exit 4."""
    import argparse
    from dataclasses import replace

    from liverplan import phantom
    from liverplan.commands import _finish
    from liverplan.errors import TumourCutError
    from liverplan.planning.planner import plan_resection

    case = phantom.ellipsoid_case(semi_axes_mm=(45.0, 35.0, 30.0), tumours=(((20.0, -5.0, 5.0), 8.0),),
                                  spacing_mm=(2.0, 2.0, 2.0), vessels=False, resolution=64)
    plan = plan_resection(case)
    assert not plan.volumetry.cuts_tumour and not any(m.cuts_tumour for m in plan.margins)
    flagged = replace(plan, volumetry=replace(plan.volumetry, cuts_tumour=True,
                                              warnings=("the resection surface passes through tumour 1 ...",)))
    args = argparse.Namespace(out=tmp_path / "out", force=False)
    with pytest.raises(TumourCutError, match="passes through tumour 1"):
        _finish(flagged, case, args, report=False, render=False)
    assert not (tmp_path / "out").exists()
    assert _finish(plan, case, args, report=False, render=False)["volumes"]["resected_ml"] > 0


def test_outputs_get_the_umask_permissions(done):
    # Label images are written from a second thread; the umask (read by setting it) is
    # read one thread at a time, so no file gets another's permissions.
    umask = os.umask(0)
    os.umask(umask)
    modes = {p.name: p.stat().st_mode & 0o777 for p in done.iterdir() if not p.name.startswith(".")}
    assert {"plan.json", "report.html", "resected.nrrd", "remnant.nrrd"} <= set(modes)
    assert set(modes.values()) == {0o666 & ~umask}, modes
