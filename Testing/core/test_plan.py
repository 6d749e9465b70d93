"""plan_resection and ResectionPlan: invariants, round trip, edits, file validation."""

from __future__ import annotations

import json

import numpy as np
import pytest

from liverplan import InputError, ResectionPlan, geometry, phantom, plan_resection
from liverplan.planning.planfile import SCHEMA_VERSION


@pytest.fixture(scope="module")
def case():
    return phantom.ellipsoid_case(
        semi_axes_mm=(60, 45, 40), tumours=(((22.0, -8.0, 6.0), 9.0),), spacing_mm=(1.5, 1.5, 1.5), resolution=128
    )


@pytest.fixture(scope="module")
def planned(case):
    calls = []
    result = plan_resection(case, mesh_resolution=(80, 80), progress=lambda f, m: calls.append((f, m)))
    return result, calls


@pytest.fixture(scope="module")
def plan(planned):
    return planned[0]


def test_plan_invariants(plan, case):
    volumes = plan.volumes
    assert volumes["resected_ml"] + volumes["remnant_ml"] == pytest.approx(volumes["total_ml"], abs=1e-9)
    assert volumes["remnant_percent"] == pytest.approx(100 * volumes["remnant_ml"] / volumes["total_ml"])
    assert volumes["total_ml"] == pytest.approx(case.truth["liver_ml"], rel=0.02)
    assert volumes["resected_ml"] > case.truth["tumour_ml"][0]
    assert len(plan.margins) == 1 and not plan.margins[0].cuts_tumour and plan.margins[0].min_mm > 0
    assert plan.surface_mesh.GetPointData().GetArray("DistanceToTumour_mm") is not None
    assert plan.contour_points.shape == (100, 3)
    for stage in ("contour", "efa", "filling", "fit", "mesh", "volumetry", "margins", "vessel contacts"):
        assert stage in plan.timings


def test_progress_is_called_per_stage_and_ends_at_one(planned):
    fractions = [f for f, _ in planned[1]]
    assert fractions == sorted(fractions) and fractions[-1] == 1.0 and len(fractions) >= 8


def test_round_trip_reproduces_volumes_and_margins_exactly(plan, case, tmp_path):
    path = tmp_path / "plan.json"
    plan.to_json(path)
    loaded = ResectionPlan.from_json(path)
    assert loaded.volumes == json.loads(path.read_text(encoding="utf-8"))["results"]["volumes"]
    np.testing.assert_array_equal(loaded.surface.control_points, plan.surface.control_points)
    again = loaded.reevaluate(case)
    assert again.volumes == plan.volumes
    assert again.margins[0].min_mm == plan.margins[0].min_mm
    assert again.margins[0].cuts_tumour == plan.margins[0].cuts_tumour


def test_moving_the_cut_away_from_the_tumour_grows_resection_and_margin(plan, case):
    surface = plan.surface
    control = surface.control_points
    normal = surface.normals(np.array([0.5]), np.array([0.5]))[0]
    edited = plan
    for i in range(control.shape[0]):
        for j in range(control.shape[1]):
            edited = edited.with_control_point(i, j, control[i, j] + 4.0 * normal)
    assert not edited.evaluated and edited.margins == ()
    edited = edited.reevaluate(case)
    assert edited.volumes["resected_ml"] > plan.volumes["resected_ml"] + 1.0
    assert edited.margins[0].min_mm > plan.margins[0].min_mm + 1.0
    assert edited.volumes["total_ml"] == plan.volumes["total_ml"]


def write_json(path, data):
    path.write_text(json.dumps(data))
    return path


def test_plan_file_errors(plan, tmp_path):
    good = json.loads(plan.to_json_string())
    corrupt = tmp_path / "a.json"
    corrupt.write_text(plan.to_json_string()[:200])
    with pytest.raises(InputError, match="not valid JSON"):
        ResectionPlan.from_json(corrupt)
    newer = dict(good, schema_version=SCHEMA_VERSION + 1)
    with pytest.raises(InputError, match="newer than this liverplan"):
        ResectionPlan.from_json(write_json(tmp_path / "b.json", newer))
    broken = json.loads(plan.to_json_string())
    broken["resections"][0]["contour"] = {"points": [[0, 0]], "efa": {}}
    with pytest.raises(InputError, match="contour.points"):
        ResectionPlan.from_json(write_json(tmp_path / "c.json", broken))
    with pytest.raises(InputError, match="format"):
        ResectionPlan.from_json(write_json(tmp_path / "d.json", {"hello": 1}))
    typo = json.loads(plan.to_json_string())
    typo["resections"][0]["parameters"]["powr"] = 0.9
    with pytest.raises(InputError, match="powr"):
        ResectionPlan.from_json(write_json(tmp_path / "e.json", typo))
    with pytest.raises(InputError, match="not found"):
        ResectionPlan.from_json(tmp_path / "missing.json")


def test_bad_parameters_are_refused(case):
    with pytest.raises(InputError, match="surface"):
        plan_resection(case, surface="spline")
    with pytest.raises(InputError, match="both reference points"):
        plan_resection(case, p_internal=(0, 0, 0))
    with pytest.raises(InputError, match="control_points"):
        plan_resection(case, method="curve")
    tumourless = phantom.ellipsoid_case(semi_axes_mm=(30, 30, 30), tumours=(), spacing_mm=3.0, resolution=32)
    with pytest.raises(InputError, match="no tumour"):
        plan_resection(tumourless)


def test_curve_method_plans_from_a_drawn_curve(case):
    # A closed curve around the tumour, on the liver surface side facing +x.
    angles = np.linspace(0, 2 * np.pi, 8, endpoint=False)
    points = np.stack([np.full(8, 50.0), 25 * np.cos(angles), 22 * np.sin(angles)], axis=1)
    curve_plan = plan_resection(case, method="curve", control_points=points, mesh_resolution=(80, 80))
    assert curve_plan.parameters.method == "curve"
    assert curve_plan.volumes["resected_ml"] + curve_plan.volumes["remnant_ml"] == pytest.approx(
        curve_plan.volumes["total_ml"]
    )
    assert curve_plan.p_internal is None and curve_plan.curve_points.shape == (8, 3)
    # The contour lies on the liver surface.
    distances = np.abs(np.sum((curve_plan.contour_points / case.truth["semi_axes_mm"]) ** 2, axis=1) - 1)
    assert distances.max() < 0.05
    assert geometry.is_closed(case.liver)


def test_an_edit_is_measured_with_the_skirt_of_the_plan(plan, case):
    assert plan.parameters.extension_mm >= max(15.0, 2 * plan.surface.fit_max_mm)
    control = plan.surface.control_points
    nudged = plan.with_control_point(1, 2, control[1, 2] + 1e-7).reevaluate(case)
    assert nudged.surface.fit_max_mm is None  # an edited surface is no longer the fit
    assert nudged.parameters.extension_mm == plan.parameters.extension_mm
    assert nudged.volumes["resected_ml"] == pytest.approx(plan.volumes["resected_ml"], abs=0.05)
    assert nudged.surface_mesh.GetNumberOfPoints() == plan.surface_mesh.GetNumberOfPoints()
