"""Automatic plans of several tumours: one resection per proposal, evaluated together.

Oracles: the tumours are analytic balls, so each tumour's margin to its resection is
checked against the distance of the in-liver surface vertices to the ball (centre distance
minus radius); with resections that do not overlap, the volumes measured with every
surface at once equal those of each proposal's own plan; the joint sphere of every tumour
(the plan of the previous release) removes more parenchyma.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

import liverplan as lp
from liverplan import layouts, phantom, plan_resection
from liverplan.kernels.geometry import points_of
from liverplan.stages.margins import in_liver_part

MARGIN = 10.0
RADIUS_MM = 60.0
#: Three tumours far apart in a liver ball, each 35 mm from the centre (20 mm deep).
TUMOURS = (((35.0, 0.0, 0.0), 5.0), ((-35.0, 0.0, 0.0), 5.0), ((0.0, 35.0, 0.0), 5.0))
MESH = (100, 100)


@pytest.fixture(scope="module")
def ball():
    return phantom.ellipsoid_case(
        semi_axes_mm=(RADIUS_MM,) * 3, tumours=TUMOURS, spacing_mm=(1.0, 1.0, 1.0), resolution=128, vessels=False
    )


@pytest.fixture(scope="module")
def automatic(ball):
    return plan_resection(ball, mesh_resolution=MESH)


def _analytic_margin(resection, case, tumour: int) -> float:
    """Smallest distance of the resection's in-liver surface to tumour ``tumour``'s ball."""
    centre, radius = TUMOURS[tumour]
    inside = points_of(in_liver_part(resection.surface_mesh, case.liver))
    return float(np.linalg.norm(inside - np.asarray(centre), axis=1).min() - radius)


@pytest.mark.slow
def test_separated_tumours_give_one_plan_with_one_resection_each(automatic, ball):
    plan = automatic
    plan.check_valid()
    assert plan.several and len(plan.resections) == 3
    assert sorted(r.tumours for r in plan.resections) == [(0,), (1,), (2,)]
    assert plan.findings == () and sorted(plan.tumour_resections) == [0, 1, 2]
    for number, resection in enumerate(plan.resections):
        proposal = resection.proposal
        assert resection.method == "auto" and proposal is not None and proposal.valid
        assert proposal.tumours == resection.tumours
        # The proposal's exact margin reaches its target, and so does the plan's margin to it.
        assert proposal.margin_mm >= proposal.target_margin_mm == MARGIN
        (tumour,) = resection.tumours
        assert plan.margins[tumour].min_mm >= MARGIN
        assert plan.tumour_resections[tumour] == number
        # Independent check: distances to the analytic ball (the tumour mesh is inscribed in it).
        assert _analytic_margin(resection, ball, tumour) >= MARGIN - 0.05
        # The surface of the proposal is the plan's (no second fit).
        np.testing.assert_array_equal(resection.surface.control_points, proposal.plan.surface.control_points)
    # The resections do not overlap: measured together, each equals its proposal's own plan.
    assert plan.volumes["overlap_ml"] == 0.0
    for entry, resection in zip(plan.resection_volumes, plan.resections):
        assert entry["resected_ml"] == pytest.approx(resection.proposal.resected_ml, rel=0.01)
    v = plan.volumetry
    assert v.resected_voxels + v.remnant_voxels == v.total_voxels
    assert plan.volumes["resected_ml"] == pytest.approx(sum(e["resected_ml"] for e in plan.resection_volumes))


@pytest.mark.slow
def test_the_joint_sphere_removes_more(automatic, ball):
    (joint,) = lp.propose_resections(ball, margin_mm=MARGIN, groups=[(0, 1, 2)], mesh_resolution=MESH)
    assert joint.valid and joint.margin_mm >= MARGIN
    assert automatic.volumes["resected_ml"] < joint.resected_ml


@pytest.mark.slow
def test_each_resection_carries_its_trade_off_in_the_summary(automatic):
    summary = json.loads(json.dumps(automatic.summary()))
    assert "proposal" not in summary  # one per resection, not one for the plan
    for entry, resection in zip(summary["resections"], automatic.resections):
        proposal = entry["proposal"]
        assert proposal["tumours"] == [t + 1 for t in resection.tumours]  # numbered for people
        assert [row["margin_mm"] for row in proposal["trade_off"]] == [1.0, 5.0, 10.0]
        volumes = [row["predicted_resected_ml"] for row in proposal["trade_off"]]
        assert volumes == sorted(volumes)  # each millimetre of margin costs parenchyma
        assert proposal["margin_mm"] >= MARGIN


@pytest.mark.slow
def test_an_auto_resection_uses_the_proposal_for_its_tumours(ball):
    """An "auto" resection next to two hand-placed spheres: the proposal is searched on the
    whole case for its tumour (so it keeps clear of the others) and attached."""
    directions = np.array([(-1.0, 0.0, 0.0), (0.0, 1.0, 0.0)])
    specs = [dict(method="auto", tumours=[0])] + [
        dict(method="sphere", p_external=d * 70.0, p_internal=d * 25.0, tumours=[t]) for t, d in zip((1, 2), directions)
    ]
    plan = plan_resection(ball, resections=specs, mesh_resolution=MESH)
    plan.check_valid()
    first = plan.resections[0]
    assert first.method == "auto" and first.proposal is not None and first.proposal.tumours == (0,)
    (alone,) = lp.propose_resections(ball, margin_mm=MARGIN, groups=[(0,)], mesh_resolution=MESH)
    np.testing.assert_allclose(first.p_external, alone.p_external)
    assert first.proposal.radius_mm == pytest.approx(alone.radius_mm)
    assert plan.margins[0].min_mm >= MARGIN and _analytic_margin(first, ball, 0) >= MARGIN - 0.05
    assert [r.proposal is None for r in plan.resections] == [False, True, True]
    assert "proposal" in plan.summary()["resections"][0] and "proposal" not in plan.summary()["resections"][1]


@pytest.fixture(scope="module")
def pair():
    """Two tumours far apart (the first two of TUMOURS): the automatic plan has 2 resections."""
    case = phantom.ellipsoid_case(
        semi_axes_mm=(RADIUS_MM,) * 3, tumours=TUMOURS[:2], spacing_mm=(1.0, 1.0, 1.0), resolution=96, vessels=False
    )
    return case, plan_resection(case, mesh_resolution=(80, 80))


@pytest.mark.slow
def test_report_of_two_automatic_resections(pair):
    import base64

    from liverplan import render, report

    from .test_report import decode_png, parse

    case, plan = pair
    assert len(plan.resections) == 2 and all(r.proposal is not None for r in plan.resections)
    text = report.report_html(plan, case, render=render.opengl_available(), size=(320, 240))
    page = parse(text)
    sections = [a for tag, a in page.attributes if tag == "section" and "resection" in a.get("class", "")]
    assert [s["data-resection"] for s in sections] == ["resection 1", "resection 2"]
    cells = {key: float(value) for key, (value, _) in page.cells.items() if value.lstrip("-").replace(".", "", 1).isdigit()}
    # The combined numbers and the overlap, each resection's volume, exclusive volume and margins.
    assert cells["volumes.overlap_ml"] == plan.volumes["overlap_ml"]
    assert cells["volumes.resected_ml"] == plan.volumes["resected_ml"]
    for number, entry in enumerate(plan.resection_volumes):
        assert cells[f"resections.{number}.resected_ml"] == entry["resected_ml"]
        assert cells[f"resections.{number}.exclusive_ml"] == entry["exclusive_ml"]
        for tumour, margin in enumerate(entry["margins_mm"]):
            assert cells[f"resections.{number}.margins_mm.{tumour}"] == margin
        # Its proposal's trade-off table: predicted volume at 1, 5, 10 mm (10 mm is the target).
        for index, row in enumerate(plan.resections[number].proposal.trade_off):
            assert cells[f"resections.{number}.proposal.trade_off.{index}.predicted_resected_ml"] == row["predicted_resected_ml"]
    assert text.count('class="trade-off"') == 2 and "10 mm (target)" in text
    # Each resection's own P_E and radius.
    p_external = [json.loads(value) for key, (value, _) in page.cells.items() if key == "geometry.p_external"]
    assert p_external  # the cells share a key: the last section's is kept
    np.testing.assert_allclose(p_external[-1], plan.resections[1].p_external)
    # No broken image: every image is a PNG that decodes; one resectogram per resection.
    images = [a for tag, a in page.attributes if tag == "img"]
    assert sum("resectogram" in a.get("class", "") for a in images) == 2
    for attributes in images:
        source = attributes["src"]
        assert source.startswith("data:image/png;base64,")
        assert decode_png(base64.b64decode(source.split(",", 1)[1])).size > 0


def test_report_shows_the_findings_of_an_invalid_plan():
    from liverplan import report

    from .test_report import parse

    case = phantom.ellipsoid_case(
        semi_axes_mm=(RADIUS_MM,) * 3, tumours=TUMOURS[:2], spacing_mm=(1.5, 1.5, 1.5), resolution=64, vessels=False
    )
    direction = np.array([1.0, 0.0, 0.0])
    plan = plan_resection(
        case, resections=[dict(method="sphere", p_external=direction * 70.0, p_internal=direction * 25.0, tumours=[0])],
        mesh_resolution=(60, 60),
    )
    assert plan.findings and "tumour 2" in plan.findings[0]
    text = report.report_html(plan, case, render=False)
    parse(text)
    assert f"{plan.findings[0]}: the plan is invalid" in text


def test_report_says_a_margin_loss_once():
    """A hand-placed sphere whose Bezier fit loses margin (test_proposal's slab case): the
    plan warns, and the report says it once, in its resection's section."""
    from liverplan import report

    from .test_proposal import _slab_case
    from .test_report import parse

    case = _slab_case(12.0, 6.0)
    p_external = np.array([3.0, -2.0, 0.25])
    radius = np.linalg.norm(points_of(case.tumours[0]) - p_external, axis=1).max() + MARGIN
    plan = plan_resection(case, p_internal=p_external + radius * np.array([0.0, 0.0, -1.0]), p_external=p_external,
                          mesh_resolution=(100, 100), placement="paper")
    assert any(lp.plan.MARGIN_LOSS_PHRASE in w for w in plan.warnings)
    text = report.report_html(plan, case, render=False)
    page = parse(text)
    assert text.count('id="margin-loss"') == 1
    assert " ".join(page.text).count("designed for") == 1  # shown once (the summary JSON keeps the warning)


@pytest.mark.slow
def test_command_line_plans_separated_tumours_with_one_resection_each(pair, tmp_path, capsys):
    from liverplan import io
    from liverplan.cli import main
    from liverplan.commands import EXIT_OK

    case, _ = pair
    folder = tmp_path / "case"
    folder.mkdir()
    io.write_mesh(case.liver, folder / "liver.vtk")
    for number, tumour in enumerate(case.tumours):
        io.write_mesh(tumour, folder / f"tumour{number}.stl")
    common = ["--no-report", "--quiet", "--resolution", "80,80", "--json"]
    assert main(["plan", str(folder), "--out", str(tmp_path / "auto"), *common]) == EXIT_OK
    summary = json.loads(capsys.readouterr().out)
    assert summary["valid"] and len(summary["resections"]) == 2
    assert sorted(r["tumours"] for r in summary["resections"]) == [[1], [2]]
    assert all(r["proposal"]["margin_mm"] >= MARGIN and r["method"] == "auto" for r in summary["resections"])
    assert min(m["min_mm"] for m in summary["margins"]) >= MARGIN
    assert (tmp_path / "auto" / "resection_surface_2.vtp").is_file()
    # One auto resection for tumour 2 next to a hand-placed sphere round tumour 1.
    from liverplan.kernels.geometry import centre_of_mass

    centre = centre_of_mass(layouts.read_case(folder).tumours[0])  # tumour 1 as the command line numbers it
    direction = centre / np.linalg.norm(centre)
    sphere = f"sphere:pi={','.join(map(str, direction * 25.0))};pe={','.join(map(str, direction * 70.0))};tumours=1"
    assert main(["plan", str(folder), "--out", str(tmp_path / "mixed"), *common, "--resection", sphere,
                 "--resection", "auto:tumours=2"]) == EXIT_OK
    mixed = json.loads(capsys.readouterr().out)
    assert [r["method"] for r in mixed["resections"]] == ["sphere", "auto"]
    assert mixed["resections"][1]["tumours"] == [2] and mixed["resections"][1]["proposal"]["tumours"] == [2]
    assert mixed["margins"][1]["min_mm"] >= MARGIN
