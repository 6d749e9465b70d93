"""Resection contours: exact sphere cut, band, closed curve, reference points, errors."""

from __future__ import annotations

import numpy as np
import pytest
import vtk
from scipy.spatial import cKDTree

from liverplan import contour, efa, phantom
from liverplan.errors import InputError
from liverplan.kernels.geometry import enclosed_volume_mm3, points_of, polydata_from_arrays, triangles_of

SEMI_AXES = np.array([90.0, 70.0, 60.0])


@pytest.fixture(scope="module")
def ellipsoid():
    return phantom.sphere_mesh((0, 0, 0), 1.0, resolution=128, semi_axes=SEMI_AXES)


@pytest.fixture(scope="module")
def two_lobes():
    return phantom.liver_like_case(resolution=128, spacing_mm=4.0).liver


def distance_to_mesh(mesh, points) -> np.ndarray:
    """Distance of each point to the mesh, by VTK's cell locator (the oracle)."""
    locator = vtk.vtkCellLocator()
    locator.SetDataSet(mesh)
    locator.BuildLocator()
    closest, cell, sub, dist2 = [0.0, 0.0, 0.0], vtk.reference(0), vtk.reference(0), vtk.reference(0.0)
    result = []
    for point in points:
        locator.FindClosestPoint(point, closest, cell, sub, dist2)
        result.append(np.sqrt(float(dist2)))
    return np.array(result)


def hausdorff(a, b) -> float:
    return max(cKDTree(b).query(a)[0].max(), cKDTree(a).query(b)[0].max())


def mean_edge(mesh) -> float:
    points, triangles = points_of(mesh), triangles_of(mesh)
    return float(np.linalg.norm(points[np.roll(triangles, -1, axis=1)] - points[triangles], axis=2).mean())


def crossing_edges(mesh, center, radius) -> np.ndarray:
    """Lengths of the mesh edges with one end inside the sphere and one outside."""
    points, triangles = points_of(mesh), triangles_of(mesh)
    inside = np.linalg.norm(points - center, axis=1) < radius
    edges = np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]])
    crossing = edges[inside[edges[:, 0]] != inside[edges[:, 1]]]
    return np.linalg.norm(points[crossing[:, 0]] - points[crossing[:, 1]], axis=1)


def crossing_edge_max(mesh, center, radius) -> float:
    """The longest crossing edge: the mesh's edge length where the sphere cuts it."""
    return float(crossing_edges(mesh, center, radius).max())


def sphere_through(p_external, direction, radius):
    """An internal point at ``radius`` from ``p_external`` along ``direction``."""
    direction = np.asarray(direction, dtype=np.float64)
    return np.asarray(p_external, dtype=np.float64) + radius * direction / np.linalg.norm(direction)


# -- exact cut -----------------------------------------------------------------------------


def test_cut_points_lie_on_the_sphere_and_on_the_mesh(ellipsoid):
    p_external = np.array([150.0, 40.0, 30.0])
    p_internal = np.array([35.0, -10.0, 5.0])
    loop = contour.spherical_contour(ellipsoid, p_internal, p_external)
    radius = np.linalg.norm(p_internal - p_external)
    assert loop.closed and loop.sphere_radius_mm == pytest.approx(radius)
    np.testing.assert_array_equal(loop.sphere_center, p_external)
    on_sphere = np.abs(np.linalg.norm(loop.points - p_external, axis=1) - radius) / radius
    assert on_sphere.max() < 1e-9
    assert distance_to_mesh(ellipsoid, loop.points).max() < 1e-9 * radius
    # Ordered: consecutive points are on edges of one triangle, never farther than an edge.
    steps = np.linalg.norm(np.roll(loop.points, -1, axis=0) - loop.points, axis=1)
    assert steps.max() < 3 * mean_edge(ellipsoid)
    assert loop.length_mm == pytest.approx(steps.sum())
    assert len(np.unique(loop.points, axis=0)) == len(loop.points)
    assert loop.other_loops == ()
    # Counter-clockwise seen from outside the sphere: the vector area points away from P_E.
    relative = loop.points - loop.points.mean(axis=0)
    area = np.cross(relative, np.roll(relative, -1, axis=0)).sum(axis=0)
    assert np.dot(area, loop.points.mean(axis=0) - p_external) > 0


def test_plane_like_sphere_gives_the_analytic_circle():
    radius_phantom = 50.0
    mesh = phantom.sphere_mesh((0, 0, 0), radius_phantom, resolution=256)
    distance = 1e6  # the cutting sphere's centre on the z axis, far away: almost a plane
    p_external = np.array([0.0, 0.0, distance])
    p_internal = np.array([0.0, 0.0, 12.3])
    loop = contour.spherical_contour(mesh, p_internal, p_external)
    cut_radius = distance - 12.3
    # The two spheres meet in the circle of the plane z = z0 (subtracting their equations).
    z0 = (radius_phantom**2 + distance**2 - cut_radius**2) / (2 * distance)
    circle_radius = np.sqrt(radius_phantom**2 - z0**2)
    measured = np.linalg.norm(loop.points[:, :2], axis=1)
    assert measured.mean() == pytest.approx(circle_radius, rel=1e-3)
    assert measured.min() > (1 - 2e-3) * circle_radius
    # Exact points of the cut: on the (huge) sphere to rounding, near the plane to its sagitta.
    on_sphere = np.abs(np.linalg.norm(loop.points - p_external, axis=1) - cut_radius) / cut_radius
    assert on_sphere.max() < 1e-9
    assert np.abs(loop.points[:, 2] - z0).max() < circle_radius**2 / (2 * cut_radius) + 1e-9
    assert loop.length_mm == pytest.approx(2 * np.pi * circle_radius, rel=1e-3)


def test_triangle_soup_is_merged_before_cutting(ellipsoid):
    points, triangles = points_of(ellipsoid), triangles_of(ellipsoid)
    soup = polydata_from_arrays(
        points[triangles].reshape(-1, 3), np.arange(3 * len(triangles)).reshape(-1, 3)
    )
    p_external, p_internal = np.array([150.0, 40.0, 30.0]), np.array([35.0, -10.0, 5.0])
    merged = contour.spherical_contour(ellipsoid, p_internal, p_external)
    from_soup = contour.spherical_contour(soup, p_internal, p_external)
    assert len(from_soup.points) == len(merged.points)
    assert hausdorff(from_soup.points, merged.points) < 1e-9


def test_vertex_exactly_on_the_sphere_is_not_repeated():
    mesh = phantom.sphere_mesh((0, 0, 0), 50.0, resolution=32)
    vertex = points_of(mesh)[np.argmax(points_of(mesh)[:, 0])]  # (50, 0, 0), a mesh vertex
    p_external = np.array([120.0, 0.0, 0.0])
    loop = contour.spherical_contour(mesh, vertex, p_external)
    steps = np.linalg.norm(np.roll(loop.points, -1, axis=0) - loop.points, axis=1)
    assert steps.min() > 0
    assert distance_to_mesh(mesh, loop.points).max() < 1e-9


# -- loops ---------------------------------------------------------------------------------


def test_two_lobes_give_two_loops_and_the_longest_is_kept(two_lobes):
    p_external = np.array([10.0, 0.0, 200.0])  # above the groove, shifted to the x > 0 lobe
    p_internal = sphere_through(p_external, (-30.0, 0.0, -155.0), 155.0)  # aims at the other lobe
    loop = contour.spherical_contour(two_lobes, p_internal, p_external)
    assert len(loop.other_loops) == 1
    other = loop.other_loops[0]
    assert loop.points[:, 0].min() > 0 and other[:, 0].max() < 0  # one loop per lobe
    assert loop.length_mm > 1.05 * contour._polyline_length(other)


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_tied_loops_are_broken_by_the_internal_point(two_lobes, side):
    p_external = np.array([0.0, 0.0, 200.0])  # symmetric: both lobes give the same length
    p_internal = sphere_through(p_external, (side * 30.0, 0.0, -155.0), 155.0)
    loop = contour.spherical_contour(two_lobes, p_internal, p_external)
    assert len(loop.other_loops) == 1
    assert np.sign(loop.points[:, 0].mean()) == side
    assert loop.length_mm == pytest.approx(contour._polyline_length(loop.other_loops[0]), rel=1e-6)


# -- band ----------------------------------------------------------------------------------


def test_band_and_cut_agree(ellipsoid):
    p_external = np.array([150.0, 40.0, 30.0])
    p_internal = np.array([35.0, -10.0, 5.0])
    cut = contour.spherical_contour(ellipsoid, p_internal, p_external)
    band = contour.spherical_contour(ellipsoid, p_internal, p_external, mode="band")
    assert band.closed and band.sphere_radius_mm == cut.sphere_radius_mm
    assert hausdorff(band.points, cut.points) < crossing_edge_max(ellipsoid, p_external, cut.sphere_radius_mm)
    # Band points are mesh vertices within the band.
    vertex_distance = cKDTree(points_of(ellipsoid)).query(band.points)[0]
    assert vertex_distance.max() == 0.0
    local_edge = crossing_edges(ellipsoid, p_external, cut.sphere_radius_mm).mean()
    radial = np.abs(np.linalg.norm(band.points - p_external, axis=1) - band.sphere_radius_mm)
    assert radial.max() < 0.5 * local_edge
    # Ordered along the contour: no jump longer than the documented gap bound.
    steps = np.linalg.norm(np.roll(band.points, -1, axis=0) - band.points, axis=1)
    assert steps.max() <= contour.MAX_GAP_EDGES * local_edge


@pytest.mark.parametrize("radius", [155.0, 158.0])
def test_band_on_a_non_convex_liver_keeps_two_loops(two_lobes, radius):
    # At radius 158 the two loops pass within 10 mm of each other (three mesh edges) across
    # the groove: grouping by proximity alone would join them.
    p_external = np.array([10.0, 0.0, 200.0])
    p_internal = sphere_through(p_external, (-30.0, 0.0, -155.0), radius)
    cut = contour.spherical_contour(two_lobes, p_internal, p_external)
    band = contour.spherical_contour(two_lobes, p_internal, p_external, mode="band", thickness_mm=1.5)
    assert len(cut.other_loops) == 1 and len(band.other_loops) == 1
    assert hausdorff(band.points, cut.points) < crossing_edge_max(two_lobes, p_external, cut.sphere_radius_mm)


def test_band_ordering_falls_back_to_the_cut_order_for_a_folded_contour(two_lobes):
    # A sphere centred in the groove meets the surface in a saddle-shaped loop whose
    # projection on its best-fit plane folds, so the angular order has gaps.
    p_external = np.array([0.0, -120.0, 20.0])
    p_internal = np.array([0.0, -40.0, 20.0])
    cut = contour.spherical_contour(two_lobes, p_internal, p_external)
    band = contour.spherical_contour(two_lobes, p_internal, p_external, mode="band", thickness_mm=2.0)
    lengths = crossing_edges(two_lobes, p_external, cut.sphere_radius_mm)
    bound = contour.MAX_GAP_EDGES * lengths.mean()
    assert contour._max_gap(contour._angular_order(band.points)) > bound  # the fallback was needed
    assert hausdorff(band.points, cut.points) < lengths.max()
    steps = np.linalg.norm(np.roll(band.points, -1, axis=0) - band.points, axis=1)
    assert steps.max() <= bound


def test_too_thin_band_is_a_broken_loop(ellipsoid):
    p_external = np.array([150.0, 40.0, 30.0])
    p_internal = np.array([35.0, -10.0, 5.0])
    with pytest.raises(InputError, match="increase thickness_mm"):
        contour.spherical_contour(ellipsoid, p_internal, p_external, mode="band", thickness_mm=0.01)


# -- initial reference points --------------------------------------------------------------


@pytest.fixture(scope="module")
def symmetric_case():
    # A mesh symmetric about its centre (centres of mass are the analytic centres), with
    # vertices at x = +-90 (66 meridians, 33 parallels): its bounding box spans l = 180 mm.
    liver = phantom.sphere_mesh((0, 0, 0), 1.0, resolution=66, semi_axes=SEMI_AXES)
    tumour = phantom.sphere_mesh((30.0, -15.0, 10.0), 15.0, resolution=32)
    return liver, tumour


@pytest.mark.parametrize(
    ("view_up", "view_direction", "expected_external"),
    [
        # Anterior view (LPS defaults): V_nd = z x y = -x; V_c . V_nd = -30 < 0 -> alpha > pi/2
        # -> P_E = C_t - 180 * (-1, 0, 0).
        ((0, 0, 1), (0, 1, 0), (210.0, -15.0, 10.0)),
        # Posterior view, unnormalised vectors: V_nd = (0,0,2) x (0,-3,0) = (6, 0, 0);
        # V_c . V_nd = 180 > 0 -> alpha < pi/2 -> P_E = C_t + 180 * (1, 0, 0).
        ((0, 0, 2), (0, -3, 0), (210.0, -15.0, 10.0)),
        # View from the right: V_nd = z x x = +y; V_c . V_nd = -15 < 0 -> P_E = C_t - 180 * y.
        ((0, 0, 1), (1, 0, 0), (30.0, -195.0, 10.0)),
        # View from the left, looking down a little: V_nd = (0,1,1) x (-1,0,0) = (0, -1, 1);
        # V_c . V_nd = 25 > 0 -> P_E = C_t + 180 * (0, -1, 1) / sqrt(2).
        ((0, 1, 1), (-1, 0, 0), (30.0, -15.0 - 90 * np.sqrt(2), 10.0 + 90 * np.sqrt(2))),
    ],
)
def test_initial_reference_points_by_hand(symmetric_case, view_up, view_direction, expected_external):
    liver, tumour = symmetric_case
    p_internal, p_external = contour.initial_reference_points(
        liver, [tumour], view_up=view_up, view_direction=view_direction
    )
    # C_l = 0, C_t = (30, -15, 10); the liver's bounding box spans x = -90..90 (l = 180).
    np.testing.assert_allclose(p_internal, (15.0, -7.5, 5.0), atol=1e-9)
    np.testing.assert_allclose(p_external, expected_external, atol=1e-9)


def test_reference_points_for_a_tumour_at_the_centre_and_for_two_tumours(symmetric_case):
    liver, _ = symmetric_case
    central = phantom.sphere_mesh((0.0, 0.0, 0.0), 10.0, resolution=32)
    p_internal, p_external = contour.initial_reference_points(liver, central)
    # V_c = 0: alpha counts as pi/2, so P_E = C_t - l * unit(V_nd) = 0 - 180 * (-1, 0, 0).
    np.testing.assert_allclose(p_internal, 0.0, atol=1e-9)
    np.testing.assert_allclose(p_external, (180.0, 0.0, 0.0), atol=1e-9)
    # Two tumours: their joint centre of mass, each weighted by its enclosed volume.
    small = phantom.sphere_mesh((-45.0, 0.0, 0.0), 10.0, resolution=64)
    large = phantom.sphere_mesh((45.0, 0.0, 0.0), 20.0, resolution=64)
    p_internal, p_external = contour.initial_reference_points(liver, [small, large])
    v_small, v_large = enclosed_volume_mm3(small), enclosed_volume_mm3(large)
    joint = (-45.0 * v_small + 45.0 * v_large) / (v_small + v_large)  # about 35 mm: volumes ~ 1 : 8
    np.testing.assert_allclose(p_internal, (0.5 * joint, 0.0, 0.0), atol=1e-9)
    np.testing.assert_allclose(p_external, (joint + 180.0, 0.0, 0.0), atol=1e-9)


def test_reference_point_errors(symmetric_case):
    liver, tumour = symmetric_case
    with pytest.raises(InputError, match="no tumour"):
        contour.initial_reference_points(liver, [])
    with pytest.raises(InputError, match="every tumour must be a vtkPolyData surface"):
        contour.initial_reference_points(liver, [tumour, vtk.vtkPolyData()])
    with pytest.raises(InputError, match="parallel"):
        contour.initial_reference_points(liver, tumour, view_up=(0, 1, 0), view_direction=(0, 2, 0))
    with pytest.raises(InputError, match="camera up vector"):
        contour.initial_reference_points(liver, tumour, view_up=(0, np.inf, 0))


# -- closed curve --------------------------------------------------------------------------


def test_closed_curve_lies_on_the_surface_and_passes_near_the_control_points(ellipsoid):
    angle = np.linspace(0, 2 * np.pi, 7, endpoint=False)
    # Control points at the surface: a tilted loop around the x axis, scaled onto the ellipsoid.
    raw = np.column_stack([np.full(7, 40.0) + 10 * np.sin(angle), 60 * np.cos(angle), 50 * np.sin(angle)])
    control = raw / np.linalg.norm(raw / SEMI_AXES, axis=1)[:, None]
    curve = contour.closed_curve_on_surface(ellipsoid, control, samples=300)
    assert curve.closed and curve.sphere_center is None and curve.sphere_radius_mm is None
    assert len(curve.points) == 300
    assert distance_to_mesh(ellipsoid, curve.points).max() < 1e-9
    # The analytic ellipsoid is within the mesh's sagitta of the curve.
    level = np.linalg.norm(curve.points / SEMI_AXES, axis=1)
    assert np.abs(level - 1).max() < 1e-3
    spacing = curve.length_mm / 300
    assert cKDTree(curve.points).query(control)[0].max() < spacing
    assert curve.length_mm == pytest.approx(contour._polyline_length(curve.points))


def test_projection_matches_vtk_cell_locator(ellipsoid):
    rng = np.random.default_rng(4)
    queries = rng.normal(size=(200, 3)) * SEMI_AXES * rng.uniform(0.5, 1.5, (200, 1))
    mine = contour._project_to_surface(points_of(ellipsoid), triangles_of(ellipsoid), queries)
    np.testing.assert_allclose(
        np.linalg.norm(mine - queries, axis=1), distance_to_mesh(ellipsoid, queries), atol=1e-9
    )
    assert distance_to_mesh(ellipsoid, mine).max() < 1e-9


def test_closed_curve_needs_three_distinct_control_points(ellipsoid):
    control = [(90.0, 0.0, 0.0), (90.0, 0.0, 0.0), (0.0, 70.0, 0.0)]
    with pytest.raises(InputError, match="at least 3 distinct control points, got 2"):
        contour.closed_curve_on_surface(ellipsoid, control)
    with pytest.raises(InputError, match="samples"):
        contour.closed_curve_on_surface(ellipsoid, [(90, 0, 0), (0, 70, 0), (0, 0, 60)], samples=3)
    with pytest.raises(InputError, match="NaN"):
        contour.closed_curve_on_surface(ellipsoid, [(90, 0, 0), (0, np.nan, 0), (0, 0, 60)])


# -- errors of the spherical contour -------------------------------------------------------


def test_sphere_that_misses_the_liver(ellipsoid):
    with pytest.raises(InputError, match="does not meet the liver surface: move the external point"):
        contour.spherical_contour(ellipsoid, (300.0, 0, 0), (310.0, 0, 0))
    with pytest.raises(InputError, match="does not meet the liver surface"):  # the sphere holds the liver
        contour.spherical_contour(ellipsoid, (300.0, 0, 0), (0.0, 0, 0))
    with pytest.raises(InputError, match="does not meet the liver surface"):
        contour.spherical_contour(ellipsoid, (300.0, 0, 0), (310.0, 0, 0), mode="band", thickness_mm=1.0)


def test_open_surface_gives_only_fragments(ellipsoid):
    points, triangles = points_of(ellipsoid), triangles_of(ellipsoid)
    p_external = np.array([150.0, 0.0, 0.0])
    p_internal = sphere_through(p_external, (-1, 0, 0), 125.0)
    closed_loop = contour.spherical_contour(ellipsoid, p_internal, p_external)
    assert closed_loop.points[:, 1].max() > 30.0
    # Remove every triangle with a vertex at y > 20: a hole the closed loop passed through.
    kept = triangles[np.all(points[triangles][:, :, 1] <= 20.0, axis=1)]
    with pytest.raises(InputError, match="only in open fragments, not in a closed loop: close the holes"):
        contour.spherical_contour(polydata_from_arrays(points, kept), p_internal, p_external)


def test_fragments_are_kept_with_a_closed_loop(ellipsoid):
    points, triangles = points_of(ellipsoid), triangles_of(ellipsoid)
    p_external, p_internal = np.array([150.0, 40.0, 30.0]), np.array([35.0, -10.0, 5.0])
    radius = np.linalg.norm(p_internal - p_external)
    # A lone open triangle far from the liver that the sphere crosses: an open fragment.
    patch = p_external + [[0.0, 0.0, radius - 5.0], [0.0, 0.0, radius + 5.0], [8.0, 0.0, radius + 5.0]]
    mesh = polydata_from_arrays(
        np.vstack([points, patch]), np.vstack([triangles, [len(points) + np.arange(3)]])
    )
    loop = contour.spherical_contour(mesh, p_internal, p_external)
    reference = contour.spherical_contour(ellipsoid, p_internal, p_external)
    np.testing.assert_array_equal(loop.points, reference.points)
    assert len(loop.other_loops) == 1 and len(loop.other_loops[0]) == 2
    on_sphere = np.linalg.norm(loop.other_loops[0] - p_external, axis=1) / radius - 1
    assert np.abs(on_sphere).max() < 1e-9


def test_too_few_points_for_smoothing():
    coarse = phantom.sphere_mesh((0, 0, 0), 50.0, resolution=6)  # 6 meridians: 6 edges at a pole
    p_external = np.array([0.0, 0.0, 80.0])
    with pytest.raises(InputError, match=f"only 6 points; smoothing it needs at least {efa.MIN_POINTS}"):
        contour.spherical_contour(coarse, (0.0, 0.0, 40.0), p_external)


def test_non_manifold_cut_is_an_error(ellipsoid):
    points, triangles = points_of(ellipsoid), triangles_of(ellipsoid)
    p_external = np.array([150.0, 40.0, 30.0])
    radius = np.linalg.norm(np.array([35.0, -10.0, 5.0]) - p_external)
    distance = np.linalg.norm(points - p_external, axis=1)
    edges = np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]]])
    crossing = edges[(distance[edges[:, 0]] < radius) != (distance[edges[:, 1]] < radius)][0]
    fin = points[crossing].mean(axis=0) * 1.2  # a third triangle on a crossing edge
    mesh = polydata_from_arrays(np.vstack([points, fin]), np.vstack([triangles, [*crossing, len(points)]]))
    with pytest.raises(InputError, match="not a manifold"):
        contour.spherical_contour(mesh, (35.0, -10.0, 5.0), p_external)


@pytest.mark.parametrize(
    ("p_internal", "p_external", "options", "message"),
    [
        ((np.nan, 0, 0), (100.0, 0, 0), {}, "internal reference point .* is not a finite position"),
        ((0.0, 0, 0), (np.inf, 0, 0), {}, "external reference point .* is not a finite position"),
        ((0.0, 0, 0), (1e300, 0, 0), {}, "is not a finite position within"),
        ((0.0, 0), (100.0, 0, 0), {}, "must be three numbers"),
        ((100.0, 0, 0), (100.0, 0, 0), {}, "coincide"),
        ((0.0, 0, 0), (100.0, 0, 0), {"mode": "plane"}, "mode must be one of"),
        ((0.0, 0, 0), (100.0, 0, 0), {"thickness_mm": 2.0}, "thickness_mm applies to mode 'band' only"),
        (
            (0.0, 0, 0),
            (100.0, 0, 0),
            {"mode": "band", "thickness_mm": -1.0},
            "thickness_mm must be a positive",
        ),
    ],
)
def test_spherical_contour_input_errors(ellipsoid, p_internal, p_external, options, message):
    with pytest.raises(InputError, match=message):
        contour.spherical_contour(ellipsoid, p_internal, p_external, **options)


def test_liver_must_be_a_surface():
    with pytest.raises(InputError, match="vtkPolyData"):
        contour.spherical_contour(np.zeros((3, 3)), (0.0, 0, 0), (1.0, 0, 0))
    with pytest.raises(InputError, match="no triangles"):
        contour.spherical_contour(vtk.vtkPolyData(), (0.0, 0, 0), (1.0, 0, 0))


# -- real data -----------------------------------------------------------------------------


@pytest.mark.data
def test_real_liver_contour_and_smoothing(case_a):
    p_internal, p_external = contour.initial_reference_points(case_a.liver, case_a.tumours)
    loop = contour.spherical_contour(case_a.liver, p_internal, p_external)
    radius = loop.sphere_radius_mm
    assert np.abs(np.linalg.norm(loop.points - p_external, axis=1) / radius - 1).max() < 1e-9
    assert distance_to_mesh(case_a.liver, loop.points).max() < 1e-9 * radius
    series = efa.fit(loop.points)
    smooth = series.resample(100)
    assert smooth.shape == (100, 3) and np.all(np.isfinite(smooth))
    # The smoothed contour stays near the cut: within one mean mesh edge of it.
    assert cKDTree(loop.points).query(smooth)[0].max() < mean_edge(case_a.liver)
    band = contour.spherical_contour(case_a.liver, p_internal, p_external, mode="band")
    assert hausdorff(band.points, loop.points) < crossing_edge_max(case_a.liver, p_external, radius)
