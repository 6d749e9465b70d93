"""The liverplan command, run as a user runs it (subprocess): outputs, exit codes, messages."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import SimpleITK as sitk
import vtk

from liverplan import geometry, io
from liverplan.cli import main
from liverplan.commands import EXIT_INPUT, EXIT_INVALID_PLAN, EXIT_OK, EXIT_USAGE

ROOT = Path(__file__).resolve().parents[2]


def run(*args, cwd=None):
    env = dict(os.environ, PYTHONPATH=str(ROOT / "LiverResectionPlanning"))
    return subprocess.run(
        [sys.executable, "-m", "liverplan.cli", *map(str, args)], capture_output=True, text=True, encoding="utf-8", cwd=cwd, env=env,
        timeout=300,
    )


def check_outputs(folder: Path):
    summary = json.loads((folder / "plan.json").read_text(encoding="utf-8"))
    assert summary["format"] == "liverplan-resection-plan"
    volumes = summary["results"]["volumes"]
    assert volumes["resected_ml"] + volumes["remnant_ml"] == pytest.approx(volumes["total_ml"])
    surface = io.read_mesh(folder / "resection_surface.vtp")
    assert surface.GetPointData().GetArray("DistanceToTumour_mm") is not None
    reader = vtk.vtkXMLPolyDataReader()
    reader.SetFileName(str(folder / "contour.vtp"))
    reader.Update()
    assert reader.GetOutput().GetNumberOfLines() == 1
    assert reader.GetOutput().GetNumberOfPoints() == len(summary["resections"][0]["contour"]["points"])
    resected = sitk.ReadImage(str(folder / "resected.nrrd"))
    remnant = sitk.ReadImage(str(folder / "remnant.nrrd"))
    voxel_ml = np.prod(resected.GetSpacing()) / 1000
    resected_count = np.count_nonzero(sitk.GetArrayFromImage(resected))
    remnant_count = np.count_nonzero(sitk.GetArrayFromImage(remnant))
    assert resected_count * voxel_ml == pytest.approx(volumes["resected_ml"])
    assert (resected_count + remnant_count) * voxel_ml == pytest.approx(volumes["total_ml"])
    assert not np.any(sitk.GetArrayFromImage(resected) & sitk.GetArrayFromImage(remnant))
    html = (folder / "report.html").read_text(encoding="utf-8")
    assert f"{volumes['resected_ml']:.1f}" in html
    return summary


@pytest.mark.slow
def test_demo_runs_end_to_end(tmp_path):
    result = run("demo", "--out", tmp_path / "demo", "--json")
    assert result.returncode == EXIT_OK, result.stderr
    summary = json.loads(result.stdout)
    assert summary["volumes"]["remnant_percent"] > 50
    check_outputs(tmp_path / "demo")
    assert "%" in result.stderr  # progress lines


@pytest.mark.slow
@pytest.mark.data
def test_plan_and_reevaluate_real_case(tmp_path, case_a_dir, case_a):
    # The external point 60 mm from the tumour's centre along the paper's direction, the
    # sphere just holding the tumour with a 10 mm margin: one loop on this liver.
    from liverplan import contour

    p_internal, p_external = contour.initial_reference_points(case_a.liver, case_a.tumours)
    centre = geometry.centre_of_mass(case_a.tumours[0])
    direction = (p_external - centre) / np.linalg.norm(p_external - centre)
    p_external = centre + 60.0 * direction
    radius = np.linalg.norm(geometry.points_of(case_a.tumours[0]) - p_external, axis=1).max() + 10.0
    p_internal = p_external - radius * direction
    out = tmp_path / "a"
    result = run(
        "plan", case_a_dir, "--out", out, "--json", "--no-render", "--power", "0.99",
        "--pi=" + ",".join(map(str, p_internal)), "--pe=" + ",".join(map(str, p_external)),
    )
    assert result.returncode == EXIT_OK, result.stderr
    first = check_outputs(out)
    # Edit nothing, re-evaluate: identical numbers.
    again = run("reevaluate", out / "plan.json", "--case", case_a_dir, "--out", tmp_path / "b", "--json", "--no-render")
    assert again.returncode == EXIT_OK, again.stderr
    assert json.loads(again.stdout)["volumes"] == first["results"]["volumes"]
    assert first["results"]["margins"][0]["min_mm"] > 5.0
    assert not first["results"]["margins"][0]["cuts_tumour"]


def test_exit_codes_and_messages(tmp_path, capsys):
    assert main(["plan", "--out", str(tmp_path / "o")]) == EXIT_INPUT
    assert "no case given" in capsys.readouterr().err
    assert main(["plan"]) == EXIT_USAGE  # --out is required
    assert main(["frobnicate"]) == EXIT_USAGE
    assert main(["plan", str(tmp_path / "missing"), "--out", str(tmp_path / "o")]) == EXIT_INPUT
    assert "not a folder" in capsys.readouterr().err
    # A corrupt plan file and a plan from a newer schema.
    (tmp_path / "bad.json").write_text("{not json")
    assert main(["reevaluate", str(tmp_path / "bad.json"), "--case", str(tmp_path), "--out", str(tmp_path / "r")]) == EXIT_INPUT
    assert "not valid JSON" in capsys.readouterr().err
    (tmp_path / "new.json").write_text(json.dumps({"format": "liverplan-resection-plan", "schema_version": 99}))
    assert main(["reevaluate", str(tmp_path / "new.json"), "--case", str(tmp_path), "--out", str(tmp_path / "r")]) == EXIT_INPUT
    assert "update liverplan" in capsys.readouterr().err


@pytest.fixture(scope="module")
def small_case_dir(tmp_path_factory):
    from liverplan import phantom

    folder = tmp_path_factory.mktemp("case")
    case = phantom.ellipsoid_case(semi_axes_mm=(50, 40, 35), tumours=(((18, -5, 4), 8.0),), resolution=96, vessels=False)
    io.write_mesh(case.liver, folder / "liver.vtk")
    io.write_mesh(case.tumours[0], folder / "tumor.stl")
    return folder


def test_non_intersecting_sphere_and_existing_output(small_case_dir, tmp_path, capsys):
    code = main(["plan", str(small_case_dir), "--out", str(tmp_path / "x"), "--pi", "500,500,500", "--pe", "501,500,500",
                 "--no-report", "--quiet"])
    assert code == EXIT_INPUT
    assert "sphere" in capsys.readouterr().err.lower()
    occupied = tmp_path / "occupied"
    occupied.mkdir()
    (occupied / "keep.txt").write_text("precious")
    code = main(["plan", str(small_case_dir), "--out", str(occupied), "--no-report", "--quiet", "--spacing", "2"])
    assert code == EXIT_INPUT
    assert "--force" in capsys.readouterr().err
    assert (occupied / "keep.txt").read_text(encoding="utf-8") == "precious"


def test_markups_line_and_ras_frame(small_case_dir, tmp_path, capsys):
    from liverplan import contour, read_case

    case = read_case(small_case_dir)
    p_internal, p_external = contour.initial_reference_points(case.liver, case.tumours)
    markups = {
        "markups": [{
            "type": "Line", "coordinateSystem": "RAS",
            "controlPoints": [{"position": list(geometry.lps_to_ras(p)[0])} for p in (p_internal, p_external)],
        }]
    }
    (tmp_path / "line.mrk.json").write_text(json.dumps(markups))
    code = main(["plan", str(small_case_dir), "--out", str(tmp_path / "m"), "--line", str(tmp_path / "line.mrk.json"),
                 "--no-report", "--quiet", "--spacing", "2"])
    assert code == EXIT_OK, capsys.readouterr().err
    plan = json.loads((tmp_path / "m" / "plan.json").read_text(encoding="utf-8"))
    assert np.allclose(plan["resections"][0]["reference_points"]["p_internal"], p_internal)
    assert np.allclose(plan["resections"][0]["reference_points"]["p_external"], p_external)


def test_info_reports_volumes(small_case_dir, capsys):
    assert main(["info", str(small_case_dir), "--json"]) == EXIT_OK
    info = json.loads(capsys.readouterr().out)
    liver = next(row for row in info["structures"] if row["structure"] == "liver")
    truth = 4 / 3 * np.pi * 50 * 40 * 35 / 1000
    assert liver["closed"] and liver["mesh_volume_ml"] == pytest.approx(truth, rel=0.01)
    assert liver["voxel_volume_ml"] == pytest.approx(truth, rel=0.02) and info["voxels_from"] == "meshes voxelised"


def test_every_subcommand_has_help_examples():
    for command in ("plan", "demo", "info", "reevaluate", "study", "batch"):
        result = run(command, "--help")
        assert result.returncode == 0 and "examples" in result.stdout, command


def test_a_surface_that_does_not_separate_the_liver_exits_4(small_case_dir, tmp_path, capsys):
    assert main(["plan", str(small_case_dir), "--out", str(tmp_path / "p"), "--no-report", "--quiet", "--spacing", "2"]) == EXIT_OK
    plan = json.loads((tmp_path / "p" / "plan.json").read_text(encoding="utf-8"))
    control = np.array(plan["resections"][0]["surface"]["control_points"])
    centre = control.reshape(-1, 3).mean(axis=0)
    plan["resections"][0]["surface"]["control_points"] = (centre + 0.3 * (control - centre)).tolist()  # a patch inside the liver
    plan["resections"][0]["parameters"]["extension_mm"] = 0.0  # and no skirt to carry it out of the liver
    (tmp_path / "edited.json").write_text(json.dumps(plan))
    capsys.readouterr()
    code = main(["reevaluate", str(tmp_path / "edited.json"), "--case", str(small_case_dir), "--out", str(tmp_path / "r"),
                 "--no-report", "--quiet"])
    assert code == EXIT_INVALID_PLAN
    assert "does not" in capsys.readouterr().err
    assert not (tmp_path / "r" / "plan.json").exists()


def test_study_command_writes_tables_and_plots(tmp_path, capsys):
    rng = __import__("numpy").random.default_rng(3)
    lines = ["case,method,tumour,resected_ml,remnant_ml,total_ml,remnant_percent,margin_mm"]
    for index in range(12):
        total = 1500 + 100 * rng.random()
        for method, resected in (("PSR", 120 + 30 * rng.random()), ("AR", 400 + 80 * rng.random())):
            lines.append(f"c{index},{method},,{resected},{total - resected},{total},{100 * (total - resected) / total},")
            lines.append(f"c{index},{method},1,,,,,{(4 if method == 'PSR' else 12) + 3 * rng.random()}")
    (tmp_path / "m.csv").write_text("\n".join(lines) + "\n")
    assert main(["study", str(tmp_path / "m.csv"), "--out", str(tmp_path / "s"), "--json"]) == EXIT_OK
    result = json.loads(capsys.readouterr().out)
    assert {c["metric"] for c in result["comparisons"]} == {"resected_ml", "remnant_ml", "remnant_percent", "margin_mm"}
    assert (tmp_path / "s" / "results.md").is_file() and (tmp_path / "s" / "results.csv").is_file()
    assert len(list((tmp_path / "s").glob("*.png"))) == 4


def test_a_cut_through_the_tumour_exits_4_and_writes_nothing(small_case_dir, tmp_path, capsys):
    # The sphere centred at P_E passes through the tumour's centre (18, -5, 4).
    code = main(["plan", str(small_case_dir), "--out", str(tmp_path / "cut"), "--pi=18,-5,4", "--pe=100,-5,4",
                 "--no-report", "--quiet", "--spacing", "2"])
    assert code == EXIT_INVALID_PLAN
    error = capsys.readouterr().err
    assert "passes through tumour 1" in error and "move the reference points" in error
    assert not (tmp_path / "cut").exists()
