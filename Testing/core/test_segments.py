"""Vascular territories and anatomical plans on the territory phantom (exact sector volumes)."""

from __future__ import annotations

import numpy as np
import pytest
import SimpleITK as sitk

from liverplan import InputError, geometry, layouts, phantom, segments
from liverplan.cases.case import LIVER_VALUE


@pytest.fixture(scope="module")
def centred():
    """Four quarter ellipsoids, one tumour in the left-superior sector."""
    return phantom.territory_case()


@pytest.fixture(scope="module")
def centred_territories(centred):
    return segments.vascular_territories(centred.liver_label, centred.truth["branches_mm"])


def voxel_centres(image, mask):
    zyx = np.argwhere(mask)
    return geometry.index_to_physical(image, zyx[:, ::-1].astype(float))


# ----------------------------------------------------------------------------- phantom truth


def test_phantom_truth_quarters_and_caps():
    a, b, c = 90.0, 70.0, 60.0
    whole = 4 / 3 * np.pi * a * b * c / 1000
    centred = phantom.territory_case((a, b, c), tumours=(), spacing_mm=4.0)
    for volume in centred.truth["territory_ml"].values():
        assert volume == pytest.approx(whole / 4, rel=1e-12)
    # Off-centre planes: the two sectors on one side of x = x0 make a cap of height a + x0,
    # pi b c h^2 (3a - h) / (3 a^2).
    x0, z0 = 25.0, -15.0
    shifted = phantom.territory_case((a, b, c), tumours=(), split_mm=(x0, z0), spacing_mm=4.0)
    truth = shifted.truth["territory_ml"]
    h = a + x0
    cap = np.pi * b * c * h**2 * (3 * a - h) / (3 * a**2) / 1000
    assert truth["right-inferior"] + truth["right-superior"] == pytest.approx(cap, rel=1e-9)
    assert sum(truth.values()) == pytest.approx(whole, rel=1e-12)


# ----------------------------------------------------------------------------- territories


@pytest.mark.parametrize("split", [(0.0, 0.0), (25.0, -15.0)])
def test_territory_volumes_within_one_percent_of_truth(split):
    case = phantom.territory_case(split_mm=split, tumours=())
    territories = segments.vascular_territories(case.liver_label, case.truth["branches_mm"])
    assert territories.names == case.truth["territory_names"]
    for name, truth in case.truth["territory_ml"].items():
        assert territories.volumes_ml[name] == pytest.approx(truth, rel=0.01)
    # Every voxel lies in the quadrant of (x - x0, z - z0) its territory is named after.
    x0, z0 = case.truth["split_mm"]
    array = sitk.GetArrayViewFromImage(territories.labelmap)
    for name, value in zip(territories.names, territories.values, strict=True):
        points = voxel_centres(territories.labelmap, array == value)
        assert np.all((points[:, 0] > x0) == name.startswith("left"))
        assert np.all((points[:, 2] > z0) == name.endswith("superior"))


def test_territories_partition_the_parenchyma_tumours_included(centred, centred_territories):
    liver = sitk.GetArrayViewFromImage(centred.liver_label)
    territory = sitk.GetArrayViewFromImage(centred_territories.labelmap)
    assert np.array_equal(territory > 0, liver >= LIVER_VALUE)
    voxel_ml = np.prod(centred.liver_label.GetSpacing()) / 1000
    assert centred_territories.total_ml == pytest.approx(np.sum(liver >= LIVER_VALUE) * voxel_ml, rel=1e-12)


def test_nearest_branch_equals_brute_force_on_an_oblique_anisotropic_grid():
    rotation = np.linalg.qr(np.random.default_rng(4).normal(size=(3, 3)))[0]
    case = phantom.ellipsoid_case((40, 30, 25), tumours=(), spacing_mm=(1.5, 2.0, 2.5), direction=rotation.ravel(),
                                  vessels=False)  # fmt: skip
    rng = np.random.default_rng(9)
    branches = {f"b{k}": rng.normal(0, 20, size=(rng.integers(3, 30), 3)) for k in range(6)}
    territories = segments.vascular_territories(case.liver_label, branches)
    array = sitk.GetArrayViewFromImage(territories.labelmap)
    points = voxel_centres(territories.labelmap, array > 0)
    labels = array[array > 0]
    stacked = np.concatenate(list(branches.values()))
    owner = np.repeat(np.arange(1, 7), [len(p) for p in branches.values()])
    distance = np.linalg.norm(points[:, None, :] - stacked[None, :, :], axis=-1)
    assert np.array_equal(labels, owner[np.argmin(distance, axis=1)])


def test_labelled_vessel_image_gives_the_same_territories(centred, centred_territories):
    # Branches rasterised into an image: voxels at the branch points carry numbers 1..4.
    vessels = sitk.Image(centred.liver_label.GetSize(), sitk.sitkUInt8)
    vessels.CopyInformation(centred.liver_label)
    array = np.zeros(sitk.GetArrayViewFromImage(vessels).shape, np.uint8)
    for value, name in enumerate(centred.truth["territory_names"], start=1):
        index = np.round(geometry.physical_to_index(vessels, centred.truth["branches_mm"][name])).astype(int)
        array[index[:, 2], index[:, 1], index[:, 0]] = value
    image = sitk.GetImageFromArray(array)
    image.CopyInformation(vessels)
    from_image = segments.vascular_territories(centred.liver_label, image)
    assert from_image.names == ("1", "2", "3", "4") and from_image.values == (1, 2, 3, 4)
    # The voxel centres nearest to each line still lie on symmetric lines: same sectors.
    assert np.array_equal(sitk.GetArrayViewFromImage(from_image.labelmap),
                          sitk.GetArrayViewFromImage(centred_territories.labelmap))  # fmt: skip


def test_numbered_branches_keep_their_numbers(centred):
    names = centred.truth["territory_names"]
    numbered = {
        segment: centred.truth["branches_mm"][name] for segment, name in zip((2, 3, 7, 8), names, strict=True)
    }
    territories = segments.vascular_territories(centred.liver_label, numbered)
    assert territories.values == (2, 3, 7, 8) and territories.names == ("2", "3", "7", "8")
    assert set(np.unique(sitk.GetArrayViewFromImage(territories.labelmap))) == {0, 2, 3, 7, 8}
    assert territories.value_of(7) == 7 and territories.mask(8).sum() > 0


def test_bad_branches_are_refused(centred):
    with pytest.raises(InputError, match="mapping"):
        segments.vascular_territories(centred.liver_label, {})
    with pytest.raises(InputError, match="branch b"):
        segments.vascular_territories(centred.liver_label, {"a": [[0, 0, 0]], "b": [[0, 0]]})
    empty = sitk.Image(centred.liver_label.GetSize(), sitk.sitkUInt8)
    with pytest.raises(InputError, match="no parenchyma"):
        segments.vascular_territories(empty, {"a": [[0, 0, 0]]})
    with pytest.raises(InputError, match="no labelled voxel"):
        segments.vascular_territories(centred.liver_label, empty)


# ----------------------------------------------------------------------------- anatomical plans


@pytest.fixture(scope="module")
def centred_plan(centred, centred_territories):
    return segments.anatomical_plan(centred_territories, centred.tumours, liver=centred.liver)


def test_ar_plan_of_a_tumour_in_one_sector_resects_exactly_that_sector(
    centred, centred_territories, centred_plan
):
    from liverplan.stages.volumetry import Volumetry

    plan = centred_plan
    assert centred.truth["tumour_territories"] == [["left-superior"]]
    assert plan.resected_territories == ("left-superior",)
    assert plan.tumour_territories == (("left-superior",),)
    volumetry = plan.volumetry
    assert isinstance(volumetry, Volumetry)
    resected = sitk.GetArrayViewFromImage(volumetry.resected_mask) > 0
    assert np.array_equal(resected, centred_territories.mask("left-superior"))
    remnant = sitk.GetArrayViewFromImage(volumetry.remnant_mask) > 0
    assert np.array_equal(
        remnant, centred_territories.mask(["right-inferior", "right-superior", "left-inferior"])
    )
    truth = centred.truth["territory_ml"]
    assert volumetry.resected_ml == pytest.approx(truth["left-superior"], rel=0.01)
    assert volumetry.remnant_ml == pytest.approx(3 * truth["left-superior"], rel=0.01)
    assert volumetry.resected_voxels + volumetry.remnant_voxels == volumetry.total_voxels
    assert volumetry.remnant_percent == pytest.approx(75.0, abs=0.5)
    assert volumetry.tumour_ml == pytest.approx(centred.truth["tumour_ml"][0], rel=0.03)


def test_ar_margin_is_the_distance_to_the_cut_inside_the_liver(centred, centred_plan):
    from liverplan.stages.margins import Margin

    (margin,) = centred_plan.margins
    assert isinstance(margin, Margin)
    # Tumour centre (40, 0, 30), radius 12; the cut is x = 0 (z > 0) and z = 0 (x > 0): the
    # nearest cut point is (40, 0, 0), 30 - 12 = 18 mm away. The liver's own surface is
    # nearer (z = 60 sqrt(1 - (40/90)^2) = 53.7 above the centre: 11.7 mm) but is no cut.
    assert margin.min_mm == pytest.approx(18.0, abs=0.3)
    assert not margin.cuts_tumour
    np.testing.assert_allclose(margin.closest_on_surface, [40.0, 0.0, 0.0], atol=1.6)
    np.testing.assert_allclose(margin.closest_on_tumour, [40.0, 0.0, 18.0], atol=1.0)
    # Every point of the boundary is on one of the two planes.
    points = geometry.points_of(centred_plan.boundary)
    assert np.all((np.abs(points[:, 0]) < 1e-9) | (np.abs(points[:, 2]) < 1e-9))


@pytest.mark.parametrize(
    ("margin_mm", "expected"),
    [(10.0, ("left-superior",)), (20.0, ("left-inferior", "left-superior")),
     (30.0, ("right-superior", "left-inferior", "left-superior"))],
)  # fmt: skip
def test_margin_widens_the_resection_to_nearby_territories(centred, centred_territories, margin_mm, expected):
    # Tumour voxels reach z >= 18 and x >= 28: the left-inferior voxels (z = -0.75) are
    # 18.75 mm away, the right-superior ones (x = -0.75) 28.75 mm, the right-inferior 38 mm.
    plan = segments.anatomical_plan(centred_territories, centred.tumours, margin_mm=margin_mm)
    assert plan.resected_territories == expected
    assert plan.margin_mm == margin_mm
    assert plan.volumetry.resected_ml == pytest.approx(
        sum(centred_territories.volumes_ml[name] for name in expected), rel=1e-12
    )


def test_two_tumours_in_two_sectors(centred):
    from liverplan import study

    case = phantom.territory_case(
        tumours=(((40.0, 0.0, 30.0), 10.0), ((-45.0, 10.0, -25.0), 8.0)), spacing_mm=2.0
    )
    territories = segments.vascular_territories(case.liver_label, case.truth["branches_mm"])
    plan = segments.anatomical_plan(territories, case.tumours)
    assert plan.resected_territories == ("right-inferior", "left-superior")
    assert plan.tumour_territories == (("left-superior",), ("right-inferior",))
    assert len(plan.margins) == 2
    # Nearest cut points (40, 0, 0) and (-45, 10, 0): 20 and 17 mm from the spheres.
    assert plan.margins[0].min_mm == pytest.approx(20.0, abs=0.3)
    assert plan.margins[1].min_mm == pytest.approx(17.0, abs=0.3)
    rows = study.plan_rows(case.name, "AR", plan.volumetry, plan.margins)
    assert [row["tumour"] for row in rows] == ["", "1", "2"]
    assert rows[0]["remnant_percent"] == pytest.approx(50.0, abs=0.5)


def test_tumours_from_the_label_image_only(centred, centred_territories, centred_plan):
    plan = segments.anatomical_plan(centred_territories)
    assert plan.resected_territories == centred_plan.resected_territories
    assert plan.volumetry.resected_voxels == centred_plan.volumetry.resected_voxels
    assert plan.margins[0].min_mm == pytest.approx(18.0, abs=1.0)


def test_a_tumour_reaching_every_territory_leaves_no_anatomical_plan():
    from liverplan import InvalidPlanError

    case = phantom.territory_case(tumours=(((0.0, 0.0, 0.0), 10.0),), spacing_mm=3.0)
    assert len(case.truth["tumour_territories"][0]) == 4
    territories = segments.vascular_territories(case.liver_label, case.truth["branches_mm"])
    with pytest.raises(InvalidPlanError, match="every territory"):
        segments.anatomical_plan(territories, case.tumours)


def test_bad_plan_inputs_are_refused(centred, centred_territories):
    with pytest.raises(InputError, match="margin_mm"):
        segments.anatomical_plan(centred_territories, centred.tumours, margin_mm=-1)
    with pytest.raises(InputError, match="vascular_territories"):
        segments.anatomical_plan(centred.liver_label, centred.tumours)
    outside = phantom.sphere_mesh((500.0, 0.0, 0.0), 5.0)
    with pytest.raises(InputError, match="tumour 2"):
        segments.anatomical_plan(centred_territories, [centred.tumours[0], outside])


def test_couinaud_segments_from_a_case_folder_are_the_territories(tmp_path):
    """Segments S1..S4 are the phantom's four sectors: the plan removes the tumour-holding ones, exactly."""

    from .test_case_cli import write_masks

    # A tumour across the x = 0 plane in the superior half: it holds S2 and S4.
    case = phantom.territory_case((60, 45, 40), (((2.0, 0.0, 16.0), 8.0),), spacing_mm=1.5)
    array = sitk.GetArrayFromImage(case.liver_label)
    sector = write_masks(tmp_path, case, array)
    read = layouts.read_case(tmp_path)
    assert read.segments is not None
    territories = segments.couinaud_territories(read.labelmap(), read.segments)
    assert territories.names == ("S1", "S2", "S3", "S4")
    plan = segments.anatomical_plan(territories, read.tumours, liver=read.liver)
    assert plan.resected_territories == ("S2", "S4")
    voxel_ml = 1.5**3 / 1000
    held = (array > 0) & np.isin(sector, (2, 4))
    assert plan.volumetry.resected_voxels == np.count_nonzero(held)
    assert plan.volumetry.resected_ml == pytest.approx(territories.volumes_ml["S2"] + territories.volumes_ml["S4"], abs=1e-9)
    truth = case.truth["territory_ml"]
    assert plan.volumetry.resected_ml == pytest.approx(truth["right-superior"] + truth["left-superior"], rel=0.01)
    assert plan.volumetry.resected_ml == pytest.approx(np.count_nonzero(held) * voxel_ml)
    # Segments that miss part of the liver mask: the uncovered voxels go to the nearest segment.
    shrunk = sitk.GetArrayFromImage(read.segments)
    shrunk[:, :, :12] = 0  # x < -45 mm: the tip of the right sectors
    assert np.count_nonzero((shrunk == 0) & (array > 0)) > 1000
    image = sitk.GetImageFromArray(shrunk)
    image.CopyInformation(read.segments)
    again = segments.couinaud_territories(read.labelmap(), image)
    filled = sitk.GetArrayFromImage(again.labelmap)
    assert np.array_equal(filled > 0, array > 0)
    assert np.mean(filled[array > 0] == sector[array > 0]) > 0.999
