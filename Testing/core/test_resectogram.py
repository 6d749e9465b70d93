"""liverplan.outputs.resectogram: distances over the (u, v) square against analytic phantoms and
against the plan's own margins and vessel contacts on the real liver-case-a."""

from __future__ import annotations

import dataclasses
import io

import numpy as np
import pytest
from matplotlib import image as mimage
from scipy import ndimage

import liverplan as lp
from liverplan import Case, InputError, phantom
from liverplan.kernels.distance import ClosedSurface, exact_signed
from liverplan.planning.pipeline import PlanParameters
from liverplan.planning.plan import ResectionPlan
from liverplan.stages.surface import BezierSurface

SEMI_AXES = np.array([90.0, 70.0, 60.0])
TUMOUR_CENTRE, TUMOUR_RADIUS = np.array([30.0, -15.0, 10.0]), 15.0
PLANE_Z = 35.0  # 10 mm above the tumour's top pole
ORIGIN, SPAN_U, SPAN_V = np.array([-80.0, -65.0, PLANE_Z]), np.array([160.0, 0.0, 0.0]), np.array([0.0, 130.0, 0.0])
HEPATIC_AXIS_XY = np.array([-0.4 * 90.0, 0.2 * 70.0])  # the phantom's vertical vessel, radius 4 mm


@pytest.fixture(scope="module")
def case():
    base = phantom.ellipsoid_case(semi_axes_mm=SEMI_AXES, tumours=(), resolution=256, spacing_mm=(2.0, 2.0, 2.0))
    # A fine tumour (facets within 0.003 mm of the sphere) whose pole vertex is the point
    # nearest the plane, so the mesh's closest point is the analytic one.
    tumour = phantom.sphere_mesh(TUMOUR_CENTRE, TUMOUR_RADIUS, resolution=256)
    return Case(name="plane-phantom", liver=base.liver, tumours=[tumour], vessels=base.vessels)


@pytest.fixture(scope="module")
def flat():
    """The plane z = 35 as a bicubic Bezier patch: S(u, v) = ORIGIN + u SPAN_U + v SPAN_V."""
    t = np.arange(4) / 3.0
    net = ORIGIN + t[:, None, None] * SPAN_U + t[None, :, None] * SPAN_V
    return BezierSurface(control_points=net)


@pytest.fixture(scope="module")
def plan(flat):
    return ResectionPlan(
        case_name="plane-phantom",
        parameters=PlanParameters(mesh_resolution=(160, 130)),
        contour_points=np.zeros((8, 3)),
        efa={},
        surface=flat,
    )


@pytest.fixture(scope="module")
def rg(plan, case):
    maps = lp.resectogram(plan, case, resolution=(97, 81))
    assert isinstance(maps, tuple) and len(maps) == 1
    return maps[0]


def plane_point(u, v):
    return ORIGIN + np.multiply.outer(u, SPAN_U) + np.multiply.outer(v, SPAN_V)


def test_the_package_exposes_a_callable_module(rg):
    assert lp.resectogram.__name__ == "liverplan.outputs.resectogram"
    assert callable(lp.resectogram) and lp.resectogram.Resectogram is type(rg)
    with pytest.raises(dataclasses.FrozenInstanceError):
        rg.min_margin_mm = 0.0
    with pytest.raises(ValueError):
        rg.tumour_mm[0, 0] = 0.0


def test_samples_are_the_surface_on_its_parameter_grid(rg):
    uu, vv = np.meshgrid(rg.u, rg.v, indexing="ij")
    assert rg.u.shape == (97,) and rg.v.shape == (81,) and rg.tumour_mm.shape == (97, 81)
    np.testing.assert_allclose(rg.points_mm, plane_point(uu, vv), atol=1e-9)


def test_tumour_distance_is_the_analytic_distance_at_every_sample(rg):
    analytic = np.linalg.norm(rg.points_mm - TUMOUR_CENTRE, axis=-1) - TUMOUR_RADIUS
    assert np.abs(rg.tumour_mm - analytic).max() < 0.01
    assert np.all(rg.tumour_index == 0)


def test_exact_within_a_band_keeps_the_values_that_matter(plan, case, rg):
    banded = lp.resectogram(plan, case, resolution=(97, 81), exact_within_mm=20.0)[0]
    near = rg.tumour_mm <= 19.0
    np.testing.assert_allclose(banded.tumour_mm[near], rg.tumour_mm[near], atol=1e-9)
    # Farther: a lower bound above the band, with the right sign.
    assert np.all(banded.tumour_mm[~near] >= 19.0) and np.all(banded.tumour_mm[~near] <= rg.tumour_mm[~near] + 1e-9)
    np.testing.assert_array_equal(banded.in_liver, rg.in_liver)
    assert banded.min_margin_mm == pytest.approx(rg.min_margin_mm, abs=1e-9)


def test_in_liver_region_and_outline_match_the_analytic_ellipse(rg):
    # The plane meets the ellipsoid in the ellipse x^2/a'^2 + y^2/b'^2 = 1 at z = 35.
    shrink = np.sqrt(1.0 - (PLANE_Z / SEMI_AXES[2]) ** 2)
    a, b = SEMI_AXES[0] * shrink, SEMI_AXES[1] * shrink
    x, y = rg.points_mm[..., 0], rg.points_mm[..., 1]
    radial = np.sqrt((x / a) ** 2 + (y / b) ** 2)
    clear = np.abs(radial - 1.0) * min(a, b) > 0.1
    np.testing.assert_array_equal(rg.in_liver[clear], radial[clear] < 1.0)
    assert len(rg.outline_uv) == 1
    loop = rg.outline_uv[0]
    assert np.allclose(loop[0], loop[-1]) and len(loop) > 100
    points = plane_point(loop[:, 0], loop[:, 1])
    off_ellipse_mm = np.abs(np.sqrt((points[:, 0] / a) ** 2 + (points[:, 1] / b) ** 2) - 1.0) * min(a, b)
    assert off_ellipse_mm.max() < 0.05
    x, y = points[:, 0], points[:, 1]
    area = 0.5 * abs(np.dot(x[:-1], y[1:]) - np.dot(x[1:], y[:-1]))
    assert area == pytest.approx(np.pi * a * b, rel=2e-3)


def test_smallest_margin_mark_sits_at_the_analytic_closest_point(rg):
    foot = TUMOUR_CENTRE + [0.0, 0.0, PLANE_Z - TUMOUR_CENTRE[2]]
    assert rg.min_margin_mm == pytest.approx(PLANE_Z - TUMOUR_CENTRE[2] - TUMOUR_RADIUS, abs=0.01)
    assert np.linalg.norm(rg.min_on_surface_mm - foot) < 0.02
    assert np.linalg.norm(rg.min_on_tumour_mm - (TUMOUR_CENTRE + [0, 0, TUMOUR_RADIUS])) < 0.02
    np.testing.assert_allclose(plane_point(*rg.min_uv), rg.min_on_surface_mm, atol=1e-9)
    assert rg.min_tumour_index == 0


def test_the_vessel_crossing_is_marked_where_the_vessel_meets_the_plane(rg):
    assert set(rg.vessel_mm) == {"portal", "hepatic"} and rg.portal_mm is rg.vessel_mm["portal"]
    # The portal branch runs at z = -12: far below the plane, no crossing.
    assert rg.portal_mm.min() > 40.0
    (crossing,) = rg.crossings
    assert crossing.vessel == "hepatic" and not crossing.on_skirt
    np.testing.assert_allclose(plane_point(*crossing.uv)[:2], HEPATIC_AXIS_XY, atol=0.3)
    assert crossing.calibre_mm == pytest.approx(8.0, abs=0.2)
    # The axis (-4 mm) between samples 1.7 mm apart: bilinear values are shallower there.
    assert lp.resectogram_drawing.sample(rg.hepatic_mm, [crossing.uv[0]], [crossing.uv[1]])[0] < -2.0


def test_image_colours_follow_the_margin_steps(rg):
    from liverplan.outputs.render import margin_colours

    size = 241
    image = rg.image("tumour", size=size)
    assert image.shape == (size, size, 3) and image.dtype == np.uint8
    colours = {k: np.round(255 * np.array(c)) for k, c in margin_colours(10.0).items()}
    t = np.linspace(0.0, 1.0, size)
    uu, vv = np.meshgrid(t, t[::-1])
    analytic = np.linalg.norm(plane_point(uu, vv) - TUMOUR_CENTRE, axis=-1) - TUMOUR_RADIUS
    radial = np.hypot(plane_point(uu, vv)[..., 0] / 73.0, plane_point(uu, vv)[..., 1] / 56.8)
    # Away from the smallest-margin cross and its label (to its upper right).
    mark_x, mark_y = rg.min_uv[0] * (size - 1), (1.0 - rg.min_uv[1]) * (size - 1)
    columns, rows = np.meshgrid(np.arange(size), np.arange(size))
    marked = (columns > mark_x - 12) & (columns < mark_x + 90) & (rows > mark_y - 30) & (rows < mark_y + 12)
    inside = (radial < 0.95) & ~marked
    band = inside & (analytic > 10.5) & (analytic < 14.5)
    above = inside & (analytic > 15.5)
    assert band.sum() > 50
    assert np.mean(np.all(image[band] == colours["band"], axis=1)) > 0.95
    assert np.mean(np.all(image[above] == colours["above"], axis=1)) > 0.95
    outside = radial > 1.05
    assert np.all(image[outside].astype(int).min(axis=1) >= 150)  # pale outside the liver
    with pytest.raises(InputError, match="unknown quantity"):
        rg.image("bile")


def test_png_is_a_figure_with_one_panel_per_quantity(rg):
    pixels = mimage.imread(io.BytesIO(rg.png(panel_px=200)), format="png")
    assert pixels.shape[0] > 200 and pixels.shape[1] >= 3 * 200


def test_bad_inputs_are_refused_clearly(plan, case, flat):
    with pytest.raises(InputError, match="resolution"):
        lp.resectogram(plan, case, resolution=(4, 4))
    with pytest.raises(InputError, match="no tumour"):
        lp.resectogram(plan, dataclasses.replace(case, tumours=[]))
    with pytest.raises(InputError, match="exact_within_mm"):
        lp.resectogram(plan, case, exact_within_mm=-1.0)
    away = BezierSurface(control_points=np.asarray(flat.control_points) + [0.0, 0.0, 200.0])
    with pytest.raises(InputError, match="no part inside the liver"):
        lp.resectogram.surface_resectogram(away, case)


# ---- the real liver-case-a ----

REFERENCE = {"p_internal": (-73.7895, -220.1495, -270.1202), "p_external": (26.6927, -220.1495, -270.1202)}


@pytest.fixture(scope="module")
def real_plan(case_a):
    return lp.plan_resection(case_a, **REFERENCE)


@pytest.fixture(scope="module")
def real_rg(real_plan, case_a):
    return lp.resectogram(real_plan, case_a)[0]


@pytest.mark.data
def test_real_case_marks_the_vessel_contacts_of_the_plan(real_plan, real_rg, case_a):
    contacts = real_plan.vessel_contacts
    assert len(contacts) > 0
    assert [(c.vessel, c.index, c.calibre_mm) for c in real_rg.crossings] == [
        (c.vessel, c.index, c.calibre_mm) for c in contacts
    ]
    # Independently of the mesh clip that found them: each crossing sits in (or at the
    # wall of) its vessel on the sampled map, inside the liver.
    for crossing in real_rg.crossings:
        if crossing.on_skirt:
            continue
        u, v = [crossing.uv[0]], [crossing.uv[1]]
        assert lp.resectogram_drawing.sample(real_rg.vessel_mm[crossing.vessel], u, v)[0] < 0.5
        assert lp.resectogram_drawing.sample(real_rg.liver_mm, u, v)[0] < 0.5
    # And every sizeable in-liver region inside a vessel on the map holds a crossing.
    cell_u, cell_v = real_rg.u[1], real_rg.v[1]
    for name, values in real_rg.vessel_mm.items():
        regions, count = ndimage.label((values < 0) & real_rg.in_liver)
        marks = np.array([c.uv for c in real_rg.crossings if c.vessel == name]).reshape(-1, 2)
        for region in range(1, count + 1):
            where = np.argwhere(regions == region)
            if len(where) < 6:
                continue
            uv = where * [cell_u, cell_v]
            gaps = np.min(np.linalg.norm((uv[:, None] - marks[None]) / [cell_u, cell_v], axis=2), axis=0)
            assert gaps.min() <= 2.0, f"a {name} region of {len(where)} samples has no crossing"


@pytest.mark.data
def test_real_case_smallest_margin_agrees_with_the_plan(real_plan, real_rg, case_a):
    margin = real_plan.margins[0]
    # The plan measures at mesh vertices (patch and skirt), the map between samples of the
    # patch: the same minimum up to the mesh's spacing here (it lies on the patch).
    assert real_rg.min_margin_mm == pytest.approx(margin.min_mm, abs=0.05)
    tumour = ClosedSurface(case_a.tumours[0], "tumour")
    assert exact_signed(tumour.distance, real_rg.min_on_surface_mm[None])[0] == pytest.approx(real_rg.min_margin_mm)
    assert np.linalg.norm(real_rg.min_on_surface_mm - real_rg.min_on_tumour_mm) == pytest.approx(
        real_rg.min_margin_mm, abs=1e-6
    )


@pytest.mark.data
def test_real_case_render_draws_only_the_surface_inside_the_liver(real_plan, case_a):
    from liverplan import render
    from liverplan.kernels.geometry import points_of

    liver = ClosedSurface(case_a.liver, "liver")
    voxel_mm = max(real_plan.volumes["spacing_mm"])
    # The plan's mesh with its skirt reaches far outside the liver: the clip has work to do.
    signed = exact_signed(liver.distance, points_of(real_plan.surface_mesh))
    assert signed.max() > 10.0 * voxel_mm
    # The sides found with few exact distances are those of the exact distance everywhere.
    from liverplan.kernels.geometry import triangles_of

    inside = render._inside(liver, points_of(real_plan.surface_mesh), triangles_of(real_plan.surface_mesh))
    np.testing.assert_array_equal(inside, signed <= 0)
    (shown,) = render.visible_surfaces(real_plan, case_a)
    outside = exact_signed(liver.distance, points_of(shown))
    assert shown.GetNumberOfCells() > 1000 and outside.max() <= voxel_mm
    distances = shown.GetPointData().GetArray(render.DISTANCE_ARRAY)
    assert distances is not None and distances.GetRange()[0] == pytest.approx(real_plan.margins[0].min_mm, abs=0.5)
