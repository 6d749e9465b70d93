"""The bound grid: proven lower bounds and signs against exact VTK distances."""

from __future__ import annotations

import numpy as np
import pytest

from liverplan import phantom
from liverplan.kernels.distance import BoxBounds, ClosedSurface, closed_surface, evaluating, exact_signed
from liverplan.kernels.distance_grid import BoundGrid, nearest_marked_distances, surface_samples
from liverplan.kernels.geometry import points_of


def _check(solid: ClosedSurface, points: np.ndarray) -> tuple[float, float]:
    """Bounds and signs of the grid at ``points`` against exact distances; returns the
    mean slack of the bound and the fraction of points whose sign it proves."""
    exact = exact_signed(solid.distance, points)
    lower, sign = solid.bound_grid().lower_and_sign(points)
    assert np.all(lower >= 0)
    assert np.all(lower <= np.abs(exact)), float(np.max(lower - np.abs(exact)))
    np.testing.assert_array_equal(solid.bound_grid().lower(points), np.maximum(lower, solid.box_distance(points)))
    proven = sign != 0
    np.testing.assert_array_equal(sign[proven], np.sign(exact[proven]))
    return float(np.mean(np.abs(exact) - lower)), float(np.mean(proven))


def _around(solid: ClosedSurface, count: int, seed: int, reach: float = 30.0) -> np.ndarray:
    """Random points in the surface's box grown by ``reach`` (beyond the grid too), and
    points within 3 mm of its vertices (where bounds and signs are hardest)."""
    rng = np.random.default_rng(seed)
    box = solid.low - reach + rng.random((count, 3)) * (solid.high - solid.low + 2 * reach)
    near = solid.points[rng.integers(0, len(solid.points), count)] + rng.normal(0.0, 1.5, (count, 3))
    return np.concatenate([box, near])


@pytest.mark.parametrize("shape", [(17, 23, 11), (40, 9, 31)])
def test_nearest_marked_distances_match_scipy_edt(shape):
    """SimpleITK's Maurer map against scipy's exact EDT, on a non-cubic grid (axis order)
    with marks in clusters and alone."""
    from scipy import ndimage

    rng = np.random.default_rng(sum(shape))
    marked = np.unique(np.concatenate([
        rng.integers(0, shape, (12, 3)),
        np.clip(rng.integers(0, shape, (1, 3)) + rng.integers(-2, 3, (30, 3)), 0, np.asarray(shape) - 1),
    ]), axis=0)
    spacing = 0.7
    mask = np.ones(shape, bool)
    mask[marked[:, 0], marked[:, 1], marked[:, 2]] = False
    expected = ndimage.distance_transform_edt(mask, sampling=spacing)
    found = nearest_marked_distances(shape, marked, spacing)
    assert found.shape == shape
    np.testing.assert_allclose(found, expected, rtol=0, atol=1e-4)
    assert np.all(found[marked[:, 0], marked[:, 1], marked[:, 2]] == 0)


def test_samples_cover_every_triangle_within_delta():
    mesh = phantom.sphere_mesh((0.0, 0.0, 0.0), 10.0, resolution=12)  # 5 mm triangles
    solid = ClosedSurface(mesh, "sphere")
    delta = 0.4
    samples = surface_samples(solid.points, solid.triangles, delta)
    # Dense random points on the triangles are all within delta of a sample.
    rng = np.random.default_rng(3)
    weights = rng.dirichlet((1.0, 1.0, 1.0), size=(len(solid.triangles), 40))
    corners = solid.points[solid.triangles]
    on_surface = np.einsum("tkc,tcj->tkj", weights, corners).reshape(-1, 3)
    from scipy.spatial import cKDTree

    gap, _ = cKDTree(samples).query(on_surface)
    assert gap.max() <= delta


@pytest.mark.parametrize(
    "mesh",
    [
        phantom.sphere_mesh((3.0, -7.0, 11.0), 12.0, resolution=48),
        # Asymmetric: a flat, tilted ellipsoid and a thin cylinder (thinner than the grid's
        # step in places, where no node far from the surface is inside).
        phantom.sphere_mesh((10.0, 0.0, -4.0), 1.0, resolution=40, semi_axes=(30.0, 8.0, 3.0)),
        phantom.cylinder_mesh((0.0, 0.0, 0.0), (40.0, 25.0, -10.0), 1.2, resolution=24),
    ],
    ids=["sphere", "flat-ellipsoid", "thin-cylinder"],
)
def test_grid_bounds_and_signs_are_proven_on_phantoms(mesh):
    solid = ClosedSurface(mesh, "phantom")
    slack, proven = _check(solid, _around(solid, 4000, seed=1))
    assert proven > 0.5  # most points far from the surface get their sign from the grid
    grid = solid.bound_grid()
    assert slack < 2.0 * grid.spacing_mm + 2.0  # and the bound is useful, not just zero
    assert grid.build_seconds > 0


def test_grid_bounds_against_an_analytic_sphere():
    radius = 15.0
    solid = ClosedSurface(phantom.sphere_mesh((0.0, 0.0, 0.0), radius, resolution=96), "sphere")
    rng = np.random.default_rng(5)
    points = rng.uniform(-40.0, 40.0, (5000, 3))
    lower, sign = solid.bound_grid().lower_and_sign(points)
    # The inscribed mesh lies within 0.1 mm of the sphere: 2 mm from it, the sign is the sphere's.
    analytic = np.linalg.norm(points, axis=1) - radius
    assert np.all(lower <= np.abs(exact_signed(solid.distance, points)))
    far = np.abs(analytic) > 2.0
    assert np.all(sign[far & (sign != 0)] == np.sign(analytic[far & (sign != 0)]))


@pytest.mark.data
def test_grid_bounds_and_signs_are_proven_on_the_real_case(case_a):
    for name, mesh in [("liver", case_a.liver), ("tumour", case_a.tumours[0]), *case_a.vessels.items()]:
        solid = ClosedSurface(mesh, name)
        slack, proven = _check(solid, _around(solid, 5000, seed=2))
        assert proven > 0.4, name  # half the points are within about 2 mm of it
        # As tight on average as the nearest-vertex bound d_v - h the KD-tree gives.
        points = _around(solid, 5000, seed=2)
        exact = np.abs(exact_signed(solid.distance, points))
        vertex_lower, _ = solid.bounds(points)
        assert slack <= float(np.mean(exact - np.maximum(vertex_lower, 0.0))) + 0.5, name


def test_grid_is_built_once_per_surface():
    solid = ClosedSurface(phantom.sphere_mesh((0.0, 0.0, 0.0), 5.0, resolution=16), "sphere")
    first = solid.bound_grid()
    assert solid.bound_grid() is first and solid.grid is first and isinstance(first, BoundGrid)
    points = points_of(phantom.sphere_mesh((0.0, 0.0, 0.0), 9.0, resolution=16))
    assert np.all(first.lower(points) > 0) and np.all(first.lower_and_sign(points)[1] == 1)


@pytest.mark.parametrize("beyond", [np.inf, 6.0])
def test_nearest_vertex_bounds_are_bounds_and_at_least_the_vertex_bound(beyond):
    # Triangles of very different sizes: a coarse and a fine sphere glued by nothing but
    # the KD-tree (one mesh of both), so the largest triangle is far from most points.
    from liverplan.kernels.geometry import polydata_from_arrays, triangles_of

    coarse = phantom.sphere_mesh((0.0, 0.0, 0.0), 10.0, resolution=10)
    fine = phantom.sphere_mesh((40.0, 0.0, 0.0), 10.0, resolution=64)
    points = np.concatenate([points_of(coarse), points_of(fine)])
    triangles = np.concatenate([triangles_of(coarse), triangles_of(fine) + coarse.GetNumberOfPoints()])
    solid = ClosedSurface(polydata_from_arrays(points, triangles), "two spheres")
    probes = _around(solid, 3000, seed=4, reach=10.0)
    exact = np.abs(exact_signed(solid.distance, probes))
    local = solid.local_lower(probes, beyond=beyond)
    assert np.all(local <= exact + 1e-9)
    vertex_lower, _ = solid.bounds(probes, beyond=beyond)
    assert np.all(local >= np.minimum(vertex_lower, beyond) - 1e-9)
    # Tighter near the fine sphere, whose triangles are much smaller than the coarse one's.
    near_fine = (np.linalg.norm(probes - (40.0, 0.0, 0.0), axis=1) < 14.0) & (exact < min(beyond, 4.0))
    assert near_fine.sum() > 100
    assert np.mean(local[near_fine] - vertex_lower[near_fine]) > 0.3  # 0.55 mm measured


@pytest.mark.data
def test_nearest_vertex_bounds_on_the_real_case(case_a):
    for name, mesh in [("tumour", case_a.tumours[0]), *case_a.vessels.items()]:
        solid = ClosedSurface(mesh, name)
        probes = _around(solid, 3000, seed=6, reach=15.0)
        exact = np.abs(exact_signed(solid.distance, probes))
        local = solid.local_lower(probes, beyond=20.0)
        assert np.all(local <= exact + 1e-9), name
        assert np.all(local >= np.minimum(solid.bounds(probes, beyond=20.0)[0], 20.0) - 1e-9), name


def test_grid_is_built_at_a_surface_s_second_evaluation_only():
    """A plan evaluated once (the command line) does not pay for the grid; a surface looked
    up in a second evaluation (a drag's re-evaluation) builds it; look-ups outside an
    evaluation do not count. Before it, the box's bounds are proven too."""
    mesh = phantom.sphere_mesh((0.0, 0.0, 0.0), 6.0, resolution=16)
    solid = closed_surface(mesh, "sphere")
    assert isinstance(solid.grid, BoxBounds)
    with evaluating():
        assert closed_surface(mesh, "sphere") is solid
        closed_surface(mesh, "sphere")  # the same evaluation counts once
        assert isinstance(solid.grid, BoxBounds)
    closed_surface(mesh, "sphere")  # outside an evaluation
    assert solid.evaluations == 1 and isinstance(solid.grid, BoxBounds)
    points = _around(solid, 2000, seed=4)
    exact = exact_signed(solid.distance, points)
    lower, sign = solid.grid.lower_and_sign(points)
    assert np.all(lower <= np.abs(exact)) and np.any(lower > 0)
    assert np.all(sign[sign != 0] == np.sign(exact[sign != 0])) and np.any(sign != 0)
    with evaluating():
        closed_surface(mesh, "sphere")
    assert solid.evaluations == 2 and isinstance(solid.grid, BoundGrid)
