"""The plan file: schema 1 files keep loading, schema 2 round trips, hostile documents are
refused with a message naming the field (exit 3, no traceback), and the recorded inputs'
identity is checked on re-evaluation, renamed files included."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from liverplan import InputError, ResectionPlan, io, phantom, plan_resection
from liverplan.commands import EXIT_INPUT, EXIT_INVALID_PLAN, EXIT_OK
from liverplan.planning.planfile import SCHEMA_VERSION

ROOT = Path(__file__).resolve().parents[2]
V1_FIXTURE = Path(__file__).parent / "data" / "plan-v1-ellipsoid.json"


def run(*args):
    env = dict(os.environ, PYTHONPATH=str(ROOT / "LiverResectionPlanning"))
    return subprocess.run(
        [sys.executable, "-m", "liverplan.cli", *map(str, args)], capture_output=True, text=True, encoding="utf-8", env=env, timeout=300
    )


@pytest.fixture(scope="module")
def v1_case():
    # The case the fixture was planned on (liverplan 0.1.0: this phantom, mesh 60 x 60,
    # 40 contour points, grid 20 x 20).
    return phantom.ellipsoid_case(
        semi_axes_mm=(60, 45, 40), tumours=(((22.0, -8.0, 6.0), 9.0),), spacing_mm=(1.5, 1.5, 1.5), resolution=128
    )


def test_a_version_1_file_loads_unchanged(v1_case, tmp_path):
    document = json.loads(V1_FIXTURE.read_text())
    assert document["schema_version"] == 1
    plan = ResectionPlan.from_json(V1_FIXTURE)
    assert len(plan.resections) == 1 and not plan.several
    resection = plan.resections[0]
    assert resection.method == "sphere" and resection.tumours is None
    assert plan.volumes == document["results"]["volumes"]
    assert plan.parameters.to_dict() == document["parameters"]
    np.testing.assert_array_equal(plan.surface.control_points, document["surface"]["control_points"])
    np.testing.assert_array_equal(plan.p_internal, document["reference_points"]["p_internal"])
    np.testing.assert_array_equal(plan.contour_points, document["contour"]["points"])
    assert plan.margins[0].min_mm == document["results"]["margins"][0]["min_mm"]
    # Re-evaluated on the same phantom: the numbers the old version wrote.
    again = plan.reevaluate(v1_case)
    assert again.volumes == document["results"]["volumes"]
    assert again.margins[0].min_mm == pytest.approx(document["results"]["margins"][0]["min_mm"], abs=1e-9)
    # Written again, it is a schema-2 file that loads to the same plan.
    again.to_json(tmp_path / "v2.json")
    assert json.loads((tmp_path / "v2.json").read_text())["schema_version"] == SCHEMA_VERSION == 2
    assert ResectionPlan.from_json(tmp_path / "v2.json").volumes == again.volumes


def _v2_document() -> dict:
    plan = ResectionPlan.from_json(V1_FIXTURE)
    return json.loads(plan.to_json_string())


def _set(document: dict, path: tuple, value) -> dict:
    target = document
    for key in path[:-1]:
        target = target[key]
    target[path[-1]] = value
    return document


HOSTILE = {
    "power abc": (("resections", 0, "parameters", "power"), "abc", '"power"'),
    "grid of strings": (("resections", 0, "parameters", "grid"), ["a", "b"], '"grid[0]"'),
    "grid of three": (("resections", 0, "parameters", "grid"), [5, 5, 5], '"grid"'),
    "huge grid": (("resections", 0, "parameters", "grid"), [10**9, 5], '"grid[0]"'),
    "boolean power": (("resections", 0, "parameters", "power"), True, '"power"'),
    "planning warnings 5": (("resections", 0, "planning_warnings"), 5, "planning_warnings"),
    "evaluation warnings of numbers": (("evaluation_warnings",), [1, 2], "evaluation_warnings"),
    "tumours as text": (("resections", 0, "tumours"), "0", "tumours"),
    "negative tumour": (("resections", 0, "tumours"), [-1], "tumours"),
    "control net of text": (("resections", 0, "surface", "control_points"), [["a"]], "control_points"),
    "one-row control net": (("resections", 0, "surface", "control_points"), [[[0, 0, 0]]], "control_points"),
    "reference point of two": (("resections", 0, "reference_points", "p_internal"), [1, 2], "p_internal"),
    "method cube": (("resections", 0, "method"), "cube", "method"),
    "margin of text": (("results", "margins", 0, "min_mm"), "near", "min_mm"),
    "volume of text": (("results", "volumes", "total_ml"), "big", "total_ml"),
    "no resections": (("resections",), [], "resections"),
    "timing of text": (("timings_s",), {"fit": "slow"}, "timings_s.fit"),
    "bad hash": (("case", "inputs"), {"liver": {"path": "liver.vtk", "sha256": "x"}}, "sha256"),
    "unknown field": (("surprise",), 1, "surprise"),
    "schema string": (("schema_version",), "2", "schema_version"),
}


@pytest.mark.parametrize("kind", sorted(HOSTILE))
def test_hostile_fields_are_refused_naming_the_field(kind, tmp_path):
    path, value, field = HOSTILE[kind]
    document = _set(_v2_document(), path, value)
    with pytest.raises(InputError, match=field.replace("[", r"\[").replace("]", r"\]")):
        ResectionPlan.from_json_string(json.dumps(document), source="plan.json")


def _hostile_texts() -> dict[str, tuple[str, str]]:
    good = json.dumps(_v2_document())
    return {
        "100000-deep nesting": ("[" * 100_000 + "]" * 100_000, "nested"),
        "deep nesting inside the plan": (good[:-1] + ', "x": ' + "[" * 5000 + "]" * 5000 + "}", "nested"),
        "5000-digit schema version": (good.replace('"schema_version": 2', '"schema_version": ' + "9" * 5000), "digits"),
        "NaN volume": (good.replace('"total_ml": ', '"total_ml": NaN, "x": '), "NaN"),
        "not JSON": (good[:100], "not valid JSON"),
        "a list": ("[1, 2, 3]", "format"),
    }


@pytest.mark.parametrize("kind", ["100000-deep nesting", "deep nesting inside the plan", "5000-digit schema version",
                                  "NaN volume", "not JSON", "a list"])
def test_hostile_texts_are_refused(kind):
    text, message = _hostile_texts()[kind]
    with pytest.raises(InputError, match=message):
        ResectionPlan.from_json_string(text, source="plan.json")


@pytest.mark.parametrize("kind", ["power abc", "grid of strings", "planning warnings 5"])
def test_the_command_line_exits_3_without_traceback_on_hostile_fields(kind, tmp_path):
    path, value, field = HOSTILE[kind]
    plan_file = tmp_path / "plan.json"
    plan_file.write_text(json.dumps(_set(_v2_document(), path, value)))
    result = run("reevaluate", plan_file, "--case", tmp_path, "--out", tmp_path / "out", "--quiet")
    assert result.returncode == EXIT_INPUT and "Traceback" not in result.stderr
    assert field in result.stderr


@pytest.mark.parametrize("kind", ["100000-deep nesting", "5000-digit schema version"])
def test_the_command_line_exits_3_without_traceback_on_hostile_texts(kind, tmp_path):
    plan_file = tmp_path / "plan.json"
    plan_file.write_text(_hostile_texts()[kind][0])
    result = run("reevaluate", plan_file, "--case", tmp_path, "--out", tmp_path / "out", "--quiet")
    assert result.returncode == EXIT_INPUT and "Traceback" not in result.stderr
    assert "plan.json" in result.stderr


def test_unknown_and_newer_versions_are_refused():
    for version, message in ((0, "unknown schema version"), (3, "newer than this liverplan"), (-5, "unknown")):
        document = dict(_v2_document(), schema_version=version)
        with pytest.raises(InputError, match=message):
            ResectionPlan.from_json_string(json.dumps(document))


@pytest.fixture(scope="module")
def case_dir(tmp_path_factory):
    folder = tmp_path_factory.mktemp("case")
    case = phantom.ellipsoid_case(
        semi_axes_mm=(60, 60, 60), tumours=(((35, 0, 0), 5.0), ((0, 35, 0), 5.0)), resolution=96, vessels=False
    )
    io.write_mesh(case.liver, folder / "liver.vtk")
    for number, tumour in enumerate(case.tumours):
        io.write_mesh(tumour, folder / f"tumour{number}.stl")
    return folder


def test_reevaluate_against_a_renamed_and_changed_tumour_warns(case_dir, tmp_path):
    out = tmp_path / "plan"
    result = run(
        "plan", case_dir, "--out", out, "--json", "--no-report", "--resolution", "80,80",
        "--resection", "sphere:pi=25,0,0;pe=70,0,0;tumours=2", "--resection", "sphere:pi=0,25,0;pe=0,70,0;tumours=1",
        # Equal volumes are numbered by centroid x: tumour 1 is the one at (0, 35, 0).
    )
    assert result.returncode == EXIT_OK, result.stderr
    changed = tmp_path / "changed"
    changed.mkdir()
    for name in ("liver.vtk", "tumour0.stl"):
        (changed / name).write_bytes((case_dir / name).read_bytes())
    # tumour1.stl renamed and changed (made larger: tumours are numbered by decreasing volume,
    # so it stays tumour 1 and each resection keeps its tumour).
    io.write_mesh(phantom.sphere_mesh((0, 35, 0), 6.0, resolution=24), changed / "tumour_b.stl")
    again = run("reevaluate", out / "plan.json", "--case", changed, "--out", tmp_path / "again", "--json", "--no-report")
    assert again.returncode == EXIT_OK, again.stderr
    warnings = " ".join(json.loads(again.stdout)["warnings"])
    assert "tumour:tumour1.stl (missing from the case" in warnings
    assert "tumour:tumour_b.stl (not in the plan's inputs)" in warnings
    # Renamed only (same content): said so, and the numbers are those of the plan.
    renamed = tmp_path / "renamed"
    renamed.mkdir()
    for name, new in (("liver.vtk", "liver.vtk"), ("tumour0.stl", "tumour0.stl"), ("tumour1.stl", "tumour_one.stl")):
        (renamed / new).write_bytes((case_dir / name).read_bytes())
    same = run("reevaluate", out / "plan.json", "--case", renamed, "--out", tmp_path / "same", "--json", "--no-report")
    assert same.returncode == EXIT_OK, same.stderr
    summary = json.loads(same.stdout)
    assert "renamed to tumour_one.stl, same content" in " ".join(summary["warnings"])
    assert summary["volumes"] == json.loads(result.stdout)["volumes"]


def test_command_line_resections_masks_and_a_tumour_left_in_the_remnant(case_dir, tmp_path):
    import SimpleITK as sitk

    out = tmp_path / "two"
    spec = tmp_path / "spec.json"
    spec.write_text(json.dumps({"resections": [
        {"method": "sphere", "p_internal": [25, 0, 0], "p_external": [70, 0, 0], "tumours": [2], "name": "right"},
    ]}))
    result = run("plan", case_dir, "--out", out, "--json", "--no-render", "--resolution", "80,80", "--plan-spec", spec,
                 "--resection", "sphere:pi=0,25,0;pe=0,70,0")
    assert result.returncode == EXIT_OK, result.stderr
    summary = json.loads(result.stdout)
    assert [r["name"] for r in summary["resections"]] == ["resection 1", "right"]
    # Tumours are numbered from 1 in the spec file and in the summary (tumour 1 at (0, 35, 0)).
    assert [r["tumours_removed"] for r in summary["resections"]] == [[1], [2]]
    assert [r["tumours"] for r in summary["resections"]] == [[1], [2]]
    assert [m["tumour"] for m in summary["margins"]] == [1, 2]
    labels = sitk.GetArrayFromImage(io.read_image(out / "resections.nrrd"))
    assert sorted(np.unique(labels)) == [0, 1, 2]
    assert (out / "resection_surface_2.vtp").is_file()
    report = (out / "report.html").read_text(encoding="utf-8")  # the report shows the combined numbers
    assert f"{summary['volumes']['resected_ml']:.1f}" in report
    # Edit one resection: re-plan resection 2 smaller; resection 1 keeps its volume.
    edited = run("reevaluate", out / "plan.json", "--case", case_dir, "--out", tmp_path / "edit", "--json",
                 "--no-report", "--replace-resection", "2", "sphere:pi=28,0,0;pe=70,0,0")
    assert edited.returncode == EXIT_OK, edited.stderr
    after = json.loads(edited.stdout)["resections"]
    assert after[0]["resected_ml"] == summary["resections"][0]["resected_ml"]
    assert after[1]["resected_ml"] < summary["resections"][1]["resected_ml"] - 1.0
    assert after[1]["name"] == "right" and after[1]["tumours"] == [2]
    # Only tumour 2's resection: tumour 1 stays in the remnant, exit 4 naming it, nothing written.
    invalid = run("plan", case_dir, "--out", tmp_path / "one", "--no-report", "--resolution", "80,80",
                  "--resection", "sphere:pi=25,0,0;pe=70,0,0;tumours=2")
    assert invalid.returncode == EXIT_INVALID_PLAN and "Traceback" not in invalid.stderr
    assert "tumour 1 is not removed by any resection" in invalid.stderr
    assert not (tmp_path / "one").exists()


@pytest.mark.parametrize(
    "text, message",
    [("cube:tumours=1", "sphere:, curve: or auto:"), ("sphere:pi=1,2,3", "both pi= and pe="),
     ("sphere:pi=1,2;pe=1,2,3", "X,Y,Z"), ("auto:tumours=a", "numbers"), ("auto:tumours=1;colour=red", "unknown key"),
     ("auto:tumours=5", "tumour 5 does not exist"), ("curve:tumours=1", "curve file first"),
     ("auto:tumours=0", "numbered from 1")],
)
def test_bad_resection_options_exit_3(case_dir, tmp_path, text, message):
    result = run("plan", case_dir, "--out", tmp_path / "x", "--no-report", "--resection", text)
    assert result.returncode == EXIT_INPUT and "Traceback" not in result.stderr
    assert message in result.stderr


def test_plan_resection_keeps_its_one_resection_api(v1_case):
    # The paper's placement: the v1 fixture was made before automatic proposals were the default.
    plan = plan_resection(v1_case, mesh_resolution=(60, 60), contour_points=40, grid=(20, 20), placement="paper")
    assert plan.resections[0].surface is plan.surface and plan.resection_volumes[0]["resected_ml"] == plan.volumes["resected_ml"]
    document = json.loads(V1_FIXTURE.read_text())
    assert plan.volumes == document["results"]["volumes"]  # the same numbers as liverplan 0.1.0
