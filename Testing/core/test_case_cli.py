"""The command line on case folders: label files for --liver, info's manifest and volumes, batch --force."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
import SimpleITK as sitk

from liverplan import io, phantom
from liverplan.cli import main
from liverplan.cohort.batch import BRANCHES_FILE, STATUS_FILE, run_batch
from liverplan.commands import EXIT_INPUT, EXIT_OK


@pytest.fixture(scope="module")
def label_case(tmp_path_factory):
    """A phantom as two label files (liver, tumour) and as meshes, with its truth."""
    folder = tmp_path_factory.mktemp("labels")
    case = phantom.ellipsoid_case((40, 32, 28), (((12.0, -5.0, 4.0), 7.0),), spacing_mm=1.5, resolution=96, vessels=False)
    array = sitk.GetArrayFromImage(case.liver_label)
    for name, mask in (("liver.nrrd", array > 0), ("tumour.nrrd", array >= 2)):
        image = sitk.GetImageFromArray(mask.astype(np.uint8))
        image.CopyInformation(case.liver_label)
        io.write_image(image, folder / name)
    return folder, case, array


def test_liver_option_takes_a_label_file(label_case, tmp_path, capsys):
    folder, case, _ = label_case
    code = main(["plan", "--liver", str(folder / "liver.nrrd"), "--tumour", str(folder / "tumour.nrrd"),
                 "--out", str(tmp_path / "p"), "--no-report", "--quiet", "--json"])
    assert code == EXIT_OK, capsys.readouterr().err
    summary = json.loads(capsys.readouterr().out)
    voxel_ml = 1.5**3 / 1000
    assert summary["volumes"]["total_ml"] == pytest.approx(np.count_nonzero(sitk.GetArrayFromImage(case.liver_label)) * voxel_ml)


def test_info_names_mesh_and_voxel_volumes_and_prints_the_manifest(label_case, tmp_path, capsys):
    folder, case, array = label_case
    assert main(["info", str(folder)]) == EXIT_OK
    out = capsys.readouterr().out
    assert "mesh volume" in out and "voxel volume" in out and "voxels: label image" in out
    assert "file liver.nrrd: liver" in out and "file tumour.nrrd: tumour" in out
    assert main(["info", str(folder), "--json"]) == EXIT_OK
    info = json.loads(capsys.readouterr().out)
    liver = info["structures"][0]
    assert liver["voxel_volume_ml"] == pytest.approx(np.count_nonzero(array) * 1.5**3 / 1000)
    assert liver["mesh_volume_ml"] == pytest.approx(case.truth["liver_ml"], rel=0.02)
    # The manifest as `info --manifest` prints it, saved as case.json, reads the same case.
    assert main(["info", str(folder), "--manifest"]) == EXIT_OK
    manifest = json.loads(capsys.readouterr().out)
    assert [(f["path"], f["role"]) for f in manifest["files"]] == [("liver.nrrd", "liver"), ("tumour.nrrd", "tumour")]
    copy = tmp_path / "copy"
    copy.mkdir()
    for name in ("liver.nrrd", "tumour.nrrd"):
        (copy / f"x-{name}").write_bytes((folder / name).read_bytes())
    manifest["files"] = [dict(f, path=f"x-{f['path']}") for f in manifest["files"]]
    (copy / "case.json").write_text(json.dumps(manifest))
    assert main(["info", str(copy), "--json"]) == EXIT_OK
    assert json.loads(capsys.readouterr().out)["structures"][0]["voxel_volume_ml"] == liver["voxel_volume_ml"]


def test_ambiguous_folder_exits_3_with_the_candidates(label_case, tmp_path, capsys):
    folder, _, _ = label_case
    for name in ("liver.nrrd", "tumour.nrrd"):
        (tmp_path / name).write_bytes((folder / name).read_bytes())
    (tmp_path / "liver_v2.nii.gz").write_bytes(b"")
    sitk.WriteImage(sitk.ReadImage(str(folder / "liver.nrrd")), str(tmp_path / "liver_v2.nii.gz"))
    assert main(["info", str(tmp_path)]) == EXIT_INPUT
    err = capsys.readouterr().err
    assert "two liver files" in err and "liver.nrrd" in err and "liver_v2.nii.gz" in err and "case.json" in err
    # `info --manifest` prints a draft (exit 3: it needs correcting); keep one liver and rerun.
    assert main(["info", str(tmp_path), "--manifest"]) == EXIT_INPUT
    draft = json.loads(capsys.readouterr().out)
    assert [f["path"] for f in draft["files"]] == ["liver.nrrd", "liver_v2.nii.gz", "tumour.nrrd"]
    draft["files"] = draft["files"][1:]
    (tmp_path / "case.json").write_text(json.dumps(draft))
    assert main(["info", str(tmp_path)]) == EXIT_OK
    assert "file liver_v2.nii.gz: liver" in capsys.readouterr().out


@pytest.mark.slow
def test_batch_never_overwrites_without_force_and_compares_both_anatomical_plans(tmp_path, capsys):
    case = phantom.territory_case((50, 40, 35), (((18.0, 0.0, 12.0), 7.0),), spacing_mm=2.0)
    cohort = tmp_path / "cohort"
    folder = cohort / "t1"
    folder.mkdir(parents=True)
    array = sitk.GetArrayFromImage(case.liver_label)
    write_masks(folder, case, array)
    branches = {name: points.tolist() for name, points in case.truth["branches_mm"].items()}
    (folder / BRANCHES_FILE).write_text(json.dumps(branches))
    out = tmp_path / "out"
    (out / "t1").mkdir(parents=True)
    (out / "t1" / "plan.json").write_text("{\"made\": \"by hand\"}")
    summary = run_batch(cohort, out)
    assert summary["failed"] == 1 and "did not write" in summary["failures"][0]["error"]
    assert (out / "t1" / "plan.json").read_text(encoding="utf-8") == "{\"made\": \"by hand\"}"
    summary = run_batch(cohort, out, force=True, margin_mm=0.0)
    assert summary["done"] == 1, summary["failures"]
    with open(out / "measurements.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    patient = {row["method"]: row for row in rows if not row["tumour"]}
    assert set(patient) == {"PSR", "AR", "AR-Couinaud"}
    # On this phantom the portal branches feed exactly the four sectors the segments are.
    assert float(patient["AR"]["resected_ml"]) == pytest.approx(float(patient["AR-Couinaud"]["resected_ml"]), abs=1e-9)
    # Finished: skipped without --force, re-planned with it.
    assert run_batch(cohort, out)["skipped"] == 1
    assert main(["batch", str(cohort), "--out", str(out), "--force", "--quiet", "--margin", "0"]) == EXIT_OK
    again = json.loads((out / "batch-summary.json").read_text(encoding="utf-8"))
    assert again["done"] == 1 and again["skipped"] == 0
    assert json.loads((out / "t1" / STATUS_FILE).read_text(encoding="utf-8"))["status"] == "done"


def write_masks(folder, case, array):
    """TotalSegmentator layout of a territory phantom: liver, tumour, liver_segment_1..4."""
    x0, z0 = case.truth["split_mm"]
    from liverplan.cases.phantom import _voxel_centres

    centres = _voxel_centres(case.liver_label)
    sector = 1 + 2 * (centres[..., 0] > x0) + (centres[..., 2] > z0)
    masks = {"liver.nii.gz": array > 0, "liver_tumor.nii.gz": array >= 2}
    masks |= {f"liver_segment_{n}.nii.gz": (array > 0) & (sector == n) for n in range(1, 5)}
    for name, mask in masks.items():
        image = sitk.GetImageFromArray(mask.astype(np.uint8))
        image.CopyInformation(case.liver_label)
        io.write_image(image, folder / name)
    return sector


def test_reevaluate_reads_a_ras_case_once(tmp_path, capsys):
    """A case whose case.json says RAS is converted once, whether or not --mesh-frame ras
    is also given (both say the same thing), and re-evaluates to the plan's own numbers."""
    from liverplan import geometry, layouts

    case = phantom.ellipsoid_case((40, 32, 28), (((14.0, -6.0, 5.0), 7.0),), center_mm=(30, -20, 10),
                                  spacing_mm=1.5, resolution=64, vessels=False)
    folder = tmp_path / "ras-case"
    folder.mkdir()
    io.write_mesh(geometry.flip_frame(case.liver), folder / "liver.vtk")
    io.write_mesh(geometry.flip_frame(case.tumours[0]), folder / "tumour.vtk")
    manifest = layouts.infer_manifest(folder).to_dict() | {"frame": "RAS"}
    (folder / "case.json").write_text(json.dumps(manifest))
    points = ["--pi", "30,-22,10", "--pe", "80,-26,14"]  # LPS, as the plan's options say
    assert main(["plan", str(folder), *points, "--out", str(tmp_path / "p"), "--no-report", "--quiet", "--json"]) == EXIT_OK
    planned = json.loads(capsys.readouterr().out)["volumes"]
    for frame in ([], ["--mesh-frame", "ras"]):
        out = tmp_path / f"r{len(frame)}"
        code = main(["reevaluate", str(tmp_path / "p" / "plan.json"), "--case", str(folder), *frame,
                     "--out", str(out), "--no-report", "--quiet", "--json"])
        assert code == EXIT_OK, capsys.readouterr().err
        again = json.loads(capsys.readouterr().out)["volumes"]
        assert again["resected_ml"] == pytest.approx(planned["resected_ml"], rel=1e-9)
        assert again["total_ml"] == pytest.approx(planned["total_ml"], rel=1e-9)
