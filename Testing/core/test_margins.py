"""Safety margins and vessel contacts (METHOD.md section 6).

Oracles: analytic sphere-to-plane distances and areas; a brute-force exact
point-to-triangle distance (Ericson, Real-Time Collision Detection, 5.1.5) over every
(vertex, triangle) pair; the phantom's cylindrical vessels of known radius.
"""

from __future__ import annotations

import numpy as np
import pytest
import vtk

from liverplan import phantom
from liverplan.errors import InputError
from liverplan.kernels.geometry import points_of, polydata_from_arrays, triangles_of
from liverplan.stages.margins import (
    DISTANCE_ARRAY,
    RISK_ARRAY,
    clip_inside,
    contact_counts,
    margin_map,
    risk_colours,
    safety_margins,
    vessel_contacts,
)

from .test_volumetry import plane_patch


def brute_force_distances(points: np.ndarray, mesh: vtk.vtkPolyData, *, chunk: int = 200) -> np.ndarray:
    """Exact unsigned distance of each point to a triangle mesh, over every triangle."""
    corners = points_of(mesh)[triangles_of(mesh)]
    a, b, c = corners[:, 0], corners[:, 1], corners[:, 2]
    result = np.empty(len(points))
    for start in range(0, len(points), chunk):
        p = points[start : start + chunk, None, :]
        result[start : start + chunk] = np.sqrt(_squared_distance_to_triangles(p, a, b, c).min(axis=1))
    return result


def _squared_distance_to_triangles(p, a, b, c):
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = np.sum(ab * ap, -1), np.sum(ac * ap, -1)
    bp = p - b
    d3, d4 = np.sum(ab * bp, -1), np.sum(ac * bp, -1)
    cp = p - c
    d5, d6 = np.sum(ab * cp, -1), np.sum(ac * cp, -1)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denominator = va + vb + vc
        v_face, w_face = vb / denominator, vc / denominator
        v_ab = d1 / (d1 - d3)
        w_ac = d2 / (d2 - d6)
        w_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
    closest = a + v_face[..., None] * ab + w_face[..., None] * ac
    regions = [
        ((vc <= 0) & (d1 >= 0) & (d3 <= 0), a + v_ab[..., None] * ab),
        ((vb <= 0) & (d2 >= 0) & (d6 <= 0), a + w_ac[..., None] * ac),
        ((va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0), b + w_bc[..., None] * (c - b)),
        ((d1 <= 0) & (d2 <= 0), np.broadcast_to(a, closest.shape)),
        ((d3 >= 0) & (d4 <= d3), np.broadcast_to(b, closest.shape)),
        ((d6 >= 0) & (d5 <= d6), np.broadcast_to(c, closest.shape)),
    ]
    # Later rules win: vertex regions over edge regions over the face.
    for condition, point in regions:
        closest = np.where(condition[..., None], point, closest)
    return np.sum((p - closest) ** 2, axis=-1)


TUMOUR_CENTRE = np.array([30.0, -15.0, 10.0])
TUMOUR_RADIUS = 15.0


@pytest.fixture(scope="module")
def fine_tumour():
    return phantom.sphere_mesh(TUMOUR_CENTRE, TUMOUR_RADIUS, resolution=256)


@pytest.mark.parametrize("distance", [25.0, 17.3])
def test_plane_at_known_distance_gives_the_analytic_margin(fine_tumour, distance):
    normal = np.array([1.0, 0.0, 0.0])
    surface = plane_patch(TUMOUR_CENTRE + distance * normal, normal, 40.0, 161)
    (margin,) = safety_margins(surface, [fine_tumour], threshold_mm=10.0)
    assert margin.min_mm == pytest.approx(distance - TUMOUR_RADIUS, abs=0.01)
    assert not margin.cuts_tumour and margin.penetration_mm == 0.0
    assert np.allclose(margin.closest_on_surface, TUMOUR_CENTRE + distance * normal, atol=0.3)
    assert np.allclose(margin.closest_on_tumour, TUMOUR_CENTRE + TUMOUR_RADIUS * normal, atol=0.05)
    # Area of the plane within 10 mm of the sphere: a disc of radius sqrt((10 + r)^2 - D^2).
    disc = np.pi * max(0.0, (10.0 + TUMOUR_RADIUS) ** 2 - distance**2)
    assert margin.fraction_below_threshold == pytest.approx(disc / 80.0**2, rel=0.02, abs=1e-9)
    assert margin.surface_area_mm2 == pytest.approx(80.0**2)


def _cube(centre, half: float) -> vtk.vtkPolyData:
    source = vtk.vtkCubeSource()
    source.SetCenter(*centre)
    source.SetXLength(2 * half)
    source.SetYLength(2 * half)
    source.SetZLength(2 * half)
    source.Update()
    from liverplan.kernels.geometry import clean_triangulate

    return clean_triangulate(source.GetOutput())


def test_margin_is_point_to_triangle_not_vertex_to_vertex():
    """Above the middle of a cube's face the nearest tumour point is inside a triangle,
    far from every tumour vertex."""
    cube = _cube((0.0, 0.0, 0.0), 10.0)
    surface = plane_patch((0.3, -0.2, 13.0), (0, 0, 1), 2.0, 9, spin=0.3)
    (margin,) = safety_margins(surface, cube)
    points = points_of(surface)
    exact = brute_force_distances(points, cube)
    assert margin.min_mm == pytest.approx(exact.min(), abs=1e-9)
    assert margin.min_mm == pytest.approx(3.0, abs=1e-9)
    vertex_to_vertex = np.min(np.linalg.norm(points[:, None] - points_of(cube)[None], axis=2))
    assert vertex_to_vertex > 10.0
    coarse = phantom.sphere_mesh(TUMOUR_CENTRE, TUMOUR_RADIUS, resolution=10)
    tilted = plane_patch(TUMOUR_CENTRE + (4.0, 3.0, 17.0), (0.3, 0.2, 1.0), 30.0, 41, spin=0.3)
    assert safety_margins(tilted, coarse)[0].min_mm == pytest.approx(
        brute_force_distances(points_of(tilted), coarse).min(), abs=1e-9
    )


def test_plane_through_the_tumour_is_flagged_with_a_negative_margin(fine_tumour):
    offset = 6.0
    surface = plane_patch(TUMOUR_CENTRE + (offset, 0, 0), (1, 0, 0), 40.0, 161)
    (margin,) = safety_margins(surface, [fine_tumour])
    assert margin.cuts_tumour
    assert margin.min_mm < 0
    assert margin.penetration_mm == pytest.approx(TUMOUR_RADIUS - offset, abs=0.01)
    assert margin.min_mm == pytest.approx(-margin.penetration_mm)
    assert margin.fraction_below_threshold > 0


@pytest.mark.parametrize("tumour_centre", [(0.0, 0.0, 0.0), (20.0, -20.0, 0.0)])
def test_cut_is_found_when_no_vertex_lies_inside(tumour_centre):
    """Two big triangles: the diagonal crosses a tumour at the centre, only a triangle's
    interior crosses the one off the diagonal."""
    tumour = phantom.sphere_mesh(tumour_centre, 5.0, resolution=32)
    surface = polydata_from_arrays(
        [[-50, -50, 2.0], [50, -50, 2.0], [50, 50, 2.0], [-50, 50, 2.0]], [[0, 1, 2], [0, 2, 3]]
    )
    (margin,) = safety_margins(surface, tumour)
    assert margin.cuts_tumour and margin.min_mm <= 0.0
    above = polydata_from_arrays(
        [[-50, -50, 5.5], [50, -50, 5.5], [50, 50, 5.5], [-50, 50, 5.5]], [[0, 1, 2], [0, 2, 3]]
    )
    assert not safety_margins(above, tumour)[0].cuts_tumour


def test_only_the_part_inside_the_liver_counts():
    liver = phantom.sphere_mesh((0, 0, 0), 48.0, resolution=128)
    tumour = phantom.sphere_mesh((52.0, 0.0, -6.0), 5.0, resolution=64)
    surface = plane_patch((0, 0, 0), (0, 0, 1), 70.0, 281)
    (everywhere,) = safety_margins(surface, [tumour])
    (in_liver,) = safety_margins(surface, [tumour], liver=liver)
    assert everywhere.min_mm == pytest.approx(1.0, abs=0.01)
    # Nearest in-liver point of the plane: (48, 0, 0), sqrt(4^2 + 6^2) from the centre.
    assert in_liver.min_mm == pytest.approx(np.hypot(4.0, 6.0) - 5.0, abs=0.05)
    assert in_liver.surface_area_mm2 == pytest.approx(np.pi * 48.0**2, rel=0.005)
    clipped = clip_inside(surface, liver)
    assert np.all(np.linalg.norm(points_of(clipped), axis=1) <= 48.0 + 1e-6)


def test_fraction_below_threshold_against_the_analytic_area():
    liver = phantom.sphere_mesh((0, 0, 0), 60.0, resolution=128)
    tumour = phantom.sphere_mesh((0.0, 0.0, -10.0), 8.0, resolution=128)
    surface = plane_patch((0, 0, 10.0), (0, 0, 1), 70.0, 281)
    (margin,) = safety_margins(surface, [tumour], liver=liver, threshold_mm=20.0)
    assert margin.min_mm == pytest.approx(12.0, abs=0.01)
    expected = ((20.0 + 8.0) ** 2 - 20.0**2) / (60.0**2 - 10.0**2)
    assert margin.fraction_below_threshold == pytest.approx(expected, rel=0.02)


def test_margin_map_gives_signed_distances_and_risk_classes(fine_tumour):
    surface = plane_patch(TUMOUR_CENTRE + (8.0, 0, 0), (1, 0, 0), 30.0, 61)
    before = surface.GetPointData().GetNumberOfArrays()
    mapped = margin_map(surface, [fine_tumour], threshold_mm=10.0, uncertainty_mm=5.0)
    assert surface.GetPointData().GetNumberOfArrays() == before
    values = np.array(
        [
            mapped.GetPointData().GetArray(DISTANCE_ARRAY).GetValue(i)
            for i in range(mapped.GetNumberOfPoints())
        ]
    )
    analytic = np.linalg.norm(points_of(mapped) - TUMOUR_CENTRE, axis=1) - TUMOUR_RADIUS
    assert np.allclose(values, analytic, atol=0.01)
    assert mapped.GetPointData().GetScalars().GetName() == DISTANCE_ARRAY
    risk = np.array([mapped.GetPointData().GetArray(RISK_ARRAY).GetValue(i) for i in range(len(values))])
    assert np.array_equal(risk, np.select([values < 0, values < 10, values < 15], [3, 2, 1], 0))
    colours = risk_colours(threshold_mm=10.0, uncertainty_mm=5.0)
    red, yellow = colours.GetColor(5.0), colours.GetColor(12.0)
    assert red[0] > 0.8 and red[1] < 0.2 and yellow[0] > 0.9 and yellow[1] > 0.7


@pytest.fixture(scope="module")
def vessel_phantom():
    return phantom.ellipsoid_case(vessels=True)


@pytest.mark.parametrize(
    "normal, vessel, radius",
    [
        ((1.0, 0.0, 0.0), "portal", 5.0),
        ((1.0, 1.0, 0.0), "portal", 5.0),
        ((0.0, 0.0, 1.0), "hepatic", 4.0),
        ((0.0, 1.0, 1.0), "hepatic", 4.0),
    ],
)
def test_vessel_calibre_at_the_cut(vessel_phantom, normal, vessel, radius):
    # Axes: portal along x through (0, -21, -12); hepatic along z through (-36, 14, 0).
    axis_point = {"portal": (-10.0, -21.0, -12.0), "hepatic": (-36.0, 14.0, 10.0)}[vessel]
    normal = np.asarray(normal) / np.linalg.norm(normal)
    surface = plane_patch(axis_point, normal, 30.0, 241)
    contacts = [c for c in vessel_contacts(surface, vessel_phantom.vessels) if c.vessel == vessel]
    assert len(contacts) == 1
    contact = contacts[0]
    axis = np.array([1.0, 0.0, 0.0]) if vessel == "portal" else np.array([0.0, 0.0, 1.0])
    tilt = abs(normal @ axis)
    assert contact.calibre_mm == pytest.approx(2 * radius, rel=0.015)
    assert contact.area_mm2 == pytest.approx(np.pi * radius**2 / tilt, rel=0.02)
    assert contact.equivalent_diameter_mm == pytest.approx(2 * radius / np.sqrt(tilt), rel=0.01)
    assert np.allclose(contact.centre_mm, axis_point, atol=0.1)


def test_vessel_contacts_counts_and_liver_clipping(vessel_phantom):
    surface = plane_patch((-20.0, 0.0, 0.0), (1, 0, 0), 150.0, 301)
    contacts = vessel_contacts(surface, vessel_phantom.vessels)
    assert contact_counts(contacts) == {"portal": 1}
    parallel = plane_patch((0.0, 0.0, 30.0), (0, 0, 1), 150.0, 31)
    assert contact_counts(vessel_contacts(parallel, {"portal": vessel_phantom.vessels["portal"]})) == {}
    # The portal cylinder leaves the liver at |x| = 90 mm: a cut at x = 95 meets it outside only.
    outside = plane_patch((95.0, -21.0, -12.0), (1, 0, 0), 20.0, 81)
    assert len(vessel_contacts(outside, vessel_phantom.vessels)) == 1
    with pytest.raises(InputError, match="no part inside the liver"):
        vessel_contacts(outside, vessel_phantom.vessels, liver=vessel_phantom.liver)


def test_bad_inputs_are_refused(fine_tumour):
    surface = plane_patch(TUMOUR_CENTRE + (25.0, 0, 0), (1, 0, 0), 20.0, 11)
    open_tumour = plane_patch((0, 0, 0), (0, 0, 1), 5.0, 3)
    with pytest.raises(InputError, match="not a closed surface"):
        safety_margins(surface, [open_tumour])
    with pytest.raises(InputError, match="vtkPolyData"):
        safety_margins("surface", [fine_tumour])
    with pytest.raises(InputError, match="threshold_mm"):
        safety_margins(surface, [fine_tumour], threshold_mm=-1.0)
    with pytest.raises(InputError, match="no tumour"):
        safety_margins(surface, [])
    with pytest.raises(InputError, match="no part inside the liver"):
        safety_margins(surface, [fine_tumour], liver=phantom.sphere_mesh((200, 0, 0), 10.0))
    with pytest.raises(InputError, match="dict"):
        vessel_contacts(surface, [fine_tumour])


@pytest.mark.data
def test_real_case_margin_equals_brute_force_and_meets_vessels(case_a):
    tumour = case_a.tumours[0]
    surface = plane_patch((2.0, -175.0, -270.0), (1, 0, 0), 60.0, 41)
    (margin,) = safety_margins(surface, case_a.tumours, liver=case_a.liver)
    in_liver = points_of(clip_inside(surface, case_a.liver))
    exact = brute_force_distances(in_liver, tumour)
    assert not margin.cuts_tumour
    assert margin.min_mm == pytest.approx(exact.min(), abs=1e-9)
    assert 5.0 < margin.min_mm < 15.0  # the tumour ends at x = -3.4 mm
    assert 0.0 <= margin.fraction_below_threshold <= 1.0
    big = plane_patch((2.0, -175.0, -303.0), (1, 0, 0), 160.0, 161)
    contacts = vessel_contacts(big, case_a.vessels, liver=case_a.liver)
    counts = contact_counts(contacts)
    assert counts and set(counts) <= set(case_a.vessels)
    for contact in contacts:
        low, high = np.reshape(case_a.vessels[contact.vessel].GetBounds(), (3, 2)).T
        assert np.all(contact.centre_mm >= low - 1) and np.all(contact.centre_mm <= high + 1)
        assert 0.5 < contact.calibre_mm < 40.0 and contact.area_mm2 > 0


def test_signed_distances_by_sign_propagation_equal_the_exact_ones():
    """The mesh-connectivity shortcut of distance.signed_near: exact within the band,
    the exact sign and a lower bound above the band elsewhere."""
    from liverplan.kernels.distance import ClosedSurface, longest_edge, signed_near

    liver = phantom.liver_like_case(resolution=96).liver
    # A wavy sheet through the non-convex liver: parts inside, outside and in the groove.
    u, v = np.meshgrid(np.linspace(-130, 130, 120), np.linspace(-100, 100, 90), indexing="ij")
    sheet = np.stack([u, v, 25 + 20 * np.sin(u / 25) * np.cos(v / 30)], axis=-1).reshape(-1, 3)
    from liverplan.kernels.grids import grid_triangles

    mesh = polydata_from_arrays(sheet, grid_triangles(120, 90))
    solid = ClosedSurface(liver, "liver")
    band = longest_edge(mesh)
    exact = signed_near(solid, sheet, None)
    fast = signed_near(solid, sheet, band, triangles_of(mesh))
    near = np.abs(exact) <= band
    assert near.any() and (~near).any() and (exact < 0).any() and (exact > 0).any()
    np.testing.assert_array_equal(np.sign(fast), np.sign(exact))
    np.testing.assert_allclose(fast[near], exact[near], atol=1e-9)
    assert np.all(np.abs(fast[~near]) > band) and np.all(np.abs(fast[~near]) <= np.abs(exact[~near]) + 1e-9)


def test_margin_map_is_exact_within_its_reach_and_bounded_beyond(fine_tumour):
    from vtk.util import numpy_support

    surface = plane_patch(TUMOUR_CENTRE + (8.0, 0, 0), (1, 0, 0), 80.0, 81)
    analytic = np.linalg.norm(points_of(surface) - TUMOUR_CENTRE, axis=1) - TUMOUR_RADIUS
    assert analytic.max() > 30.0  # some points are beyond the reach
    values = numpy_support.vtk_to_numpy(
        margin_map(surface, [fine_tumour], exact_within_mm=20.0).GetPointData().GetArray(DISTANCE_ARRAY)
    )
    exact = numpy_support.vtk_to_numpy(margin_map(surface, [fine_tumour]).GetPointData().GetArray(DISTANCE_ARRAY))
    assert np.allclose(exact, analytic, atol=0.01)
    within = exact < 20.0
    np.testing.assert_array_equal(values[within], exact[within])
    from liverplan.kernels.distance import closed_surface

    slack = closed_surface(fine_tumour, "tumour").corner_bound
    assert np.all(values[~within] >= 20.0) and np.all(values[~within] <= exact[~within] + slack)


@pytest.mark.parametrize("threshold", [6.0, 10.0, 14.0])
def test_bounded_margin_map_has_exact_classes_and_exact_distances_below_the_threshold(threshold):
    """Two analytic spheres, a plane through one of them: the map with few exact
    distances has the exact map's risk classes, its exact values below the threshold,
    and values within h / 2 elsewhere within the reach."""
    from vtk.util import numpy_support

    from liverplan.kernels.distance import closed_surface

    first = phantom.sphere_mesh(TUMOUR_CENTRE, TUMOUR_RADIUS, resolution=48)
    second = phantom.sphere_mesh(TUMOUR_CENTRE + (0.0, 40.0, 0.0), 8.0, resolution=32)
    surface = plane_patch(TUMOUR_CENTRE + (10.0, 0, 0), (1, 0, 0), 120.0, 161)
    reach = threshold + 10.0

    def arrays(mapped):
        data = mapped.GetPointData()
        return (numpy_support.vtk_to_numpy(data.GetArray(DISTANCE_ARRAY)),
                numpy_support.vtk_to_numpy(data.GetArray("MarginRisk")))

    exact, exact_risk = arrays(margin_map(surface, [first, second], threshold_mm=threshold))
    values, risk = arrays(
        margin_map(surface, [first, second], threshold_mm=threshold, exact_within_mm=reach, exact_below_mm=threshold)
    )
    assert (exact < 0).any() and (exact > reach).any() and len(np.unique(exact_risk)) == 4
    np.testing.assert_array_equal(risk, exact_risk)
    below = exact < threshold
    np.testing.assert_array_equal(values[below], exact[below])
    slack = max(closed_surface(m, "tumour").corner_bound for m in (first, second)) / 2
    within = exact < reach
    assert np.all(np.abs(values[within] - exact[within]) <= slack + 1e-9)
    assert np.all(values[~within] >= reach - slack - 1e-9)
    # Fewer exact evaluations: most of the values within the reach are not exact.
    assert np.count_nonzero(values[within & ~below] == exact[within & ~below]) < 0.5 * np.count_nonzero(within & ~below)
