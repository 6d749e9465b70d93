"""Automatic proposals (METHOD.md 8): analytic optima, grouping, honest refusals, real case.

Oracles: under a flat capsule the optimum with P_E outside the liver is the hemisphere of
radius d + r + m centred on the capsule point above the tumour; on a spherical liver the
optimum is a 1-D search, done here, of the exact ball-ball lens volume along the ray. The
volumes compared are the exact liver-ball volumes of the proposed spheres (computed here
analytically), and every plan's exact margin must reach its target.
"""

from __future__ import annotations

import numpy as np
import pytest
import SimpleITK as sitk
import vtk
from scipy.optimize import minimize_scalar

import liverplan as lp
from liverplan import phantom
from liverplan.cases.case import FIRST_TUMOUR_VALUE, LIVER_VALUE, Case
from liverplan.kernels.geometry import clean_triangulate

MARGIN = 10.0


def _slab_case(depth_mm: float, radius_mm: float, *, half=(65.0, 65.0), thickness=60.0) -> Case:
    """A box liver (top face z = 0, flat) with a spherical tumour whose centre is depth_mm under it."""
    source = vtk.vtkCubeSource()
    source.SetBounds(-half[0], half[0], -half[1], half[1], -thickness, 0.0)
    source.Update()
    triangles = vtk.vtkTriangleFilter()
    triangles.SetInputData(source.GetOutput())
    subdivide = vtk.vtkLinearSubdivisionFilter()
    subdivide.SetInputConnection(triangles.GetOutputPort())
    subdivide.SetNumberOfSubdivisions(6)
    subdivide.Update()
    liver = clean_triangulate(subdivide.GetOutput())
    centre = np.array([3.0, -2.0, -depth_mm])
    tumour = phantom.sphere_mesh(centre, radius_mm, resolution=64)
    spacing = 1.0
    size = [int(2 * half[0] / spacing) + 6, int(2 * half[1] / spacing) + 6, int(thickness / spacing) + 6]
    origin = np.array([-half[0] - 2.5, -half[1] - 2.5, -thickness - 2.5])
    k, j, i = np.meshgrid(*(np.arange(n) for n in size[::-1]), indexing="ij")
    points = np.stack([i, j, k], axis=-1) * spacing + origin
    inside = np.all((points >= [-half[0], -half[1], -thickness]) & (points <= [half[0], half[1], 0.0]), axis=-1)
    array = np.where(inside, LIVER_VALUE, 0).astype(np.uint8)
    array[np.sum((points - centre) ** 2, axis=-1) <= radius_mm**2] = FIRST_TUMOUR_VALUE
    label = sitk.GetImageFromArray(array)
    label.SetOrigin(tuple(origin))
    label.SetSpacing((spacing,) * 3)
    return Case(name="slab", liver=liver, tumours=[tumour], liver_label=label)


def _cap_ml(p_external, radius) -> float:
    """Exact volume of the ball below the plane z = 0 (the slab's top), P_E above it."""
    height = float(p_external[2])
    depth = radius - height
    return np.pi * depth**2 * (3 * radius - depth) / 3.0 / 1000.0


def _lens_ml(distance, liver_radius, radius) -> float:
    """Exact volume of the intersection of two balls (radii liver_radius, radius; centres distance apart)."""
    if distance >= liver_radius + radius:
        return 0.0
    if distance <= abs(liver_radius - radius):
        return 4.0 / 3.0 * np.pi * min(liver_radius, radius) ** 3 / 1000.0
    total = liver_radius + radius - distance
    return (
        np.pi * total**2 * (distance**2 + 2 * distance * (liver_radius + radius) - 3 * (liver_radius - radius) ** 2)
        / (12.0 * distance) / 1000.0
    )


def _check_margins(proposals):
    for proposal in proposals:
        if proposal.valid:
            assert proposal.margin_mm >= proposal.target_margin_mm or proposal.message, proposal
            assert min(m.min_mm for m in proposal.plan.margins) == pytest.approx(proposal.margin_mm)
            assert proposal.margin_mm >= 1.0


@pytest.mark.slow
def test_flat_capsule_gives_the_hemisphere():
    depth, radius = 12.0, 6.0
    case = _slab_case(depth, radius)
    proposals = lp.propose_resections(case, margin_mm=MARGIN)
    assert len(proposals) == 1
    (proposal,) = proposals
    assert proposal.valid and proposal.tumours == (0,)
    optimum = 2.0 / 3.0 * np.pi * (depth + radius + MARGIN) ** 3 / 1000.0
    assert proposal.p_external[2] >= 0.0  # outside the liver
    assert _cap_ml(proposal.p_external, proposal.radius_mm) == pytest.approx(optimum, rel=0.03)
    assert proposal.margin_mm >= MARGIN
    _check_margins(proposals)
    # The trade-off table: each margin costs volume, and the rows follow the optimum.
    rows = {row["margin_mm"]: row for row in proposal.trade_off}
    assert set(rows) == {1.0, 5.0, 10.0}
    volumes = [rows[m]["predicted_resected_ml"] for m in (1.0, 5.0, 10.0)]
    assert volumes == sorted(volumes)
    for m in (1.0, 5.0, 10.0):
        assert rows[m]["predicted_resected_ml"] == pytest.approx(
            2.0 / 3.0 * np.pi * (depth + radius + m) ** 3 / 1000.0, rel=0.06
        )


@pytest.mark.slow
def test_spherical_liver_matches_the_lens_optimum():
    liver_radius, depth, radius = 60.0, 14.0, 6.0
    centre = np.array([0.0, 0.0, liver_radius - depth])
    case = phantom.ellipsoid_case((liver_radius,) * 3, tumours=((tuple(centre), radius),), vessels=False)
    (proposal,) = lp.propose_resections(case, margin_mm=MARGIN)

    def lens_along_ray(height):
        distance = liver_radius + height
        needed = distance - (liver_radius - depth) + radius + MARGIN
        return _lens_ml(distance, liver_radius, needed)

    best = minimize_scalar(lens_along_ray, bounds=(0.0, 80.0), method="bounded", options={"xatol": 1e-4})
    optimum = min(best.fun, lens_along_ray(0.0))
    achieved = _lens_ml(float(np.linalg.norm(proposal.p_external)), liver_radius, proposal.radius_mm)
    assert np.linalg.norm(proposal.p_external) >= liver_radius - 1e-6
    assert achieved == pytest.approx(optimum, rel=0.03)
    assert proposal.valid and proposal.margin_mm >= MARGIN
    _check_margins([proposal])


@pytest.mark.slow
def test_separated_tumours_get_one_resection_each():
    case = phantom.ellipsoid_case(
        (90, 70, 60), tumours=(((-40.0, 0.0, 42.0), 6.0), ((45.0, 0.0, -38.0), 6.0)), vessels=False
    )
    proposals = lp.propose_resections(case, margin_mm=MARGIN)
    assert sorted(p.tumours for p in proposals) == [(0,), (1,)]
    assert all(p.valid and p.margin_mm >= MARGIN for p in proposals)
    _check_margins(proposals)
    # Each proposal's plan holds only its own tumour on the resected side.
    for proposal in proposals:
        assert len(proposal.plan.margins) == 1


@pytest.mark.slow
def test_two_tumours_5_mm_apart_get_one_joint_resection():
    case = phantom.ellipsoid_case(
        (90, 70, 60), tumours=(((-8.0, 0.0, 44.0), 5.0), ((8.0, 0.0, 44.0), 5.0)), vessels=False
    )
    proposals = lp.propose_resections(case, margin_mm=MARGIN)
    assert [p.tumours for p in proposals] == [(0, 1)]
    (proposal,) = proposals
    assert proposal.valid and proposal.margin_mm >= MARGIN
    assert len(proposal.plan.margins) == 2 and not any(m.cuts_tumour for m in proposal.plan.margins)
    _check_margins(proposals)
    # plan_resection(case) plans that joint resection.
    plan = lp.plan_resection(case)
    assert min(m.min_mm for m in plan.margins) >= MARGIN
    assert plan.proposal is not None and plan.summary()["proposal"]["tumours"] == [1, 2]


@pytest.mark.slow
def test_deep_central_tumour_is_reported_honestly():
    case = phantom.ellipsoid_case((60, 55, 45), tumours=(((0.0, 0.0, 0.0), 18.0),), vessels=False)
    (proposal,) = lp.propose_resections(case, margin_mm=MARGIN)
    if proposal.valid:
        # A large resection: flagged below the remnant threshold, or an honest weaker margin.
        assert proposal.remnant_percent < 30.0 or proposal.message
        assert any("remnant" in w for w in proposal.warnings) or proposal.message
        _check_margins([proposal])
    else:
        assert "no parenchyma-sparing resection" in proposal.message and "keeps 10 mm" in proposal.message


def test_no_psr_below_the_minimum_margin_exits_4(tmp_path):
    # The tumour fills the liver almost to its capsule: no margin of 1 mm is possible.
    case = phantom.ellipsoid_case((40, 35, 30), tumours=(((0.0, 0.0, 0.0), 29.5),), vessels=False,
                                  spacing_mm=(1.5, 1.5, 1.5), resolution=96)
    with pytest.raises(lp.InvalidPlanError, match="no parenchyma-sparing resection"):
        lp.plan_resection(case, mesh_resolution=(60, 60))


def test_input_errors():
    case = phantom.ellipsoid_case((40, 35, 30), tumours=(((0.0, 0.0, 20.0), 4.0),), vessels=False,
                                  spacing_mm=(1.5, 1.5, 1.5), resolution=96)
    with pytest.raises(lp.InputError, match="min_margin_mm"):
        lp.propose_resections(case, margin_mm=5.0, min_margin_mm=6.0)
    with pytest.raises(lp.InputError, match="groups"):
        lp.propose_resections(case, groups=[(3,)], evaluate=False)
    with pytest.raises(lp.InputError, match="placement"):
        lp.plan_resection(case, placement="random")


def test_search_is_deterministic():
    case = phantom.ellipsoid_case((60, 50, 40), tumours=(((10.0, 0.0, 28.0), 5.0),), vessels=False,
                                  spacing_mm=(1.5, 1.5, 1.5), resolution=96)
    first = lp.propose_resections(case, evaluate=False)[0]
    again = lp.propose_resections(case, evaluate=False)[0]
    np.testing.assert_array_equal(first.p_external, again.p_external)
    assert first.radius_mm == again.radius_mm and first.trade_off == again.trade_off


@pytest.mark.slow
def test_vessel_crossings_are_reported_and_can_be_avoided():
    case = phantom.ellipsoid_case((90, 70, 60), tumours=(((30.0, -10.0, 40.0), 6.0),))
    (proposal,) = lp.propose_resections(case, margin_mm=MARGIN)
    assert proposal.valid
    assert len(proposal.vessel_crossings) == len(proposal.plan.vessel_contacts)
    for row, contact in zip(proposal.vessel_crossings, proposal.plan.vessel_contacts):
        assert row["vessel"] == contact.vessel and row["calibre_mm"] == pytest.approx(contact.calibre_mm, abs=0.01)
    limit = 0.5
    avoided = lp.propose_resections(case, margin_mm=MARGIN, avoid_vessels_mm=limit)[0]
    if avoided.valid:
        assert all(c["calibre_mm"] <= limit for c in avoided.vessel_crossings)


@pytest.mark.data
@pytest.mark.slow
def test_liver_case_a_automatic_plan_is_valid_with_the_margin(case_a):
    plan = lp.plan_resection(case_a)
    plan.check_valid()
    assert min(m.min_mm for m in plan.margins) >= MARGIN
    proposal = plan.proposal
    assert proposal is not None and proposal.valid and proposal.margin_mm >= MARGIN
    assert plan.volumes["resected_ml"] == pytest.approx(proposal.resected_ml)
    # Smaller than the hand-placed sphere of the tests and benchmarks (827 ml, 9.6 mm).
    assert plan.volumes["resected_ml"] < 827.0
    summary = plan.summary()["proposal"]
    assert [row["margin_mm"] for row in summary["trade_off"]] == [1.0, 5.0, 10.0]
    assert summary["vessel_crossings"] and all(c["calibre_mm"] > 0 for c in summary["vessel_crossings"])


def _write_case(folder, semi_axes, tumour):
    from liverplan import io

    folder.mkdir()
    case = phantom.ellipsoid_case(semi_axes, tumours=(tumour,), resolution=96, vessels=False)
    io.write_mesh(case.liver, folder / "liver.vtk")
    io.write_mesh(case.tumours[0], folder / "tumor.stl")
    return folder


def test_command_line_placement_auto_and_paper(tmp_path, capsys):
    import json

    from liverplan.cli import main
    from liverplan.commands import EXIT_OK

    folder = _write_case(tmp_path / "case", (50, 40, 35), ((10.0, -5.0, 24.0), 5.0))
    common = ["--no-report", "--quiet", "--spacing", "1.5", "--resolution", "80,80", "--json"]
    assert main(["plan", str(folder), "--out", str(tmp_path / "auto"), *common]) == EXIT_OK
    auto = json.loads(capsys.readouterr().out)
    assert auto["proposal"]["valid"] and auto["proposal"]["margin_mm"] >= MARGIN
    assert min(m["min_mm"] for m in auto["margins"]) >= MARGIN
    assert [row["margin_mm"] for row in auto["proposal"]["trade_off"]] == [1.0, 5.0, 10.0]
    assert main(["plan", str(folder), "--out", str(tmp_path / "paper"), "--placement", "paper", *common]) == EXIT_OK
    paper = json.loads(capsys.readouterr().out)
    assert "proposal" not in paper
    assert auto["volumes"]["resected_ml"] < paper["volumes"]["resected_ml"]


def test_command_line_no_psr_exits_4(tmp_path, capsys):
    from liverplan.cli import main
    from liverplan.commands import EXIT_INVALID_PLAN

    folder = _write_case(tmp_path / "case", (40, 35, 30), ((0.0, 0.0, 0.0), 29.5))
    code = main(["plan", str(folder), "--out", str(tmp_path / "p"), "--no-report", "--quiet", "--spacing", "1.5",
                 "--resolution", "60,60"])
    assert code == EXIT_INVALID_PLAN
    assert "no parenchyma-sparing resection" in capsys.readouterr().err
    assert not (tmp_path / "p").exists()


def test_a_hand_placed_sphere_whose_fit_loses_margin_is_flagged():
    case = _slab_case(12.0, 6.0)
    p_external = np.array([3.0, -2.0, 0.25])
    radius = np.linalg.norm(lp.geometry.points_of(case.tumours[0]) - p_external, axis=1).max() + MARGIN
    p_internal = p_external + radius * np.array([0.0, 0.0, -1.0])
    plan = lp.plan_resection(case, p_internal=p_internal, p_external=p_external, mesh_resolution=(100, 100),
                             placement="paper")
    kept = plan.margins[0].min_mm
    flagged = [w for w in plan.planning_warnings if "its sphere was designed for" in w]
    assert (kept < MARGIN - 0.5) == bool(flagged)
    assert kept < MARGIN - 0.5  # one bicubic patch over a near-hemisphere loses several mm
    spline = lp.plan_resection(case, p_internal=p_internal, p_external=p_external, mesh_resolution=(100, 100),
                               surface="bspline", n_control=(12, 12))
    assert spline.margins[0].min_mm > MARGIN - 0.5
    assert not [w for w in spline.planning_warnings if "its sphere was designed for" in w]
