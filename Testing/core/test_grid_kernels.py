"""The fast paths of filling and meshing against independent implementations.

Oracles: scipy's interpolating splines for the batched boundary curves, an all-pairs
intersection test for the sweep in ``is_simple``, the corner cross products written out
for ``folded_mask``, the Coons formula broadcast point by point, the full Kronecker least
squares for ``fit_bezier``'s cached pseudo-inverses, geomdl and the surface's own
derivatives for the mesh's points and normals, and fold counts for the repair.
"""

from __future__ import annotations

import numpy as np
import pytest
from geomdl import BSpline as GeomdlBSpline
from scipy.interpolate import make_interp_spline
from vtk.util.numpy_support import vtk_to_numpy

from liverplan import grids
from liverplan.errors import InputError
from liverplan.kernels.bspline import (
    averaging_knots,
    bernstein_matrix,
    chord_length_params,
    full_rank_pinv,
    sample_interpolants,
)
from liverplan.kernels.geometry import points_of
from liverplan.stages.filling import bspline_curve
from liverplan.stages.surface import BezierSurface, BSplineSurface, fit_bezier

from .test_grids import dented_boundary

RNG = np.random.default_rng(14)


def wavy_polyline(count, dimension, seed):
    """An open polyline without repeated points: a noisy helix-like curve (count, dimension)."""
    rng = np.random.default_rng(seed)
    t = np.sort(rng.uniform(0.0, 3.0, count))
    columns = [40 * np.cos(t), 30 * np.sin(1.3 * t), 10 * t][:dimension]
    return np.stack(columns, axis=1) + rng.normal(scale=0.5, size=(count, dimension))


# ---------------------------------------------------------------- sample_interpolants


@pytest.mark.parametrize("dimension", [2, 3])
def test_sample_interpolants_equal_scipy_interpolating_splines(dimension):
    curves = [wavy_polyline(count, dimension, seed) for seed, count in enumerate((4, 9, 26, 31))]
    counts = (13, 50, 7)
    sampled = sample_interpolants(curves, counts)
    for curve, per_count in zip(curves, sampled):
        # scipy's collocation solve on the same parameters and knots (bspline_curve's, in 3D)
        params = chord_length_params(curve)
        reference = make_interp_spline(params, curve, k=3, t=averaging_knots(params, 3))
        if dimension == 3:
            np.testing.assert_allclose(reference.c, bspline_curve(curve).c, atol=1e-9)
        for count, samples in zip(counts, per_count):
            assert samples.shape == (count, dimension)
            np.testing.assert_allclose(samples, reference(np.linspace(0.0, 1.0, count)), atol=1e-9)
            np.testing.assert_array_equal(samples[[0, -1]], curve[[0, -1]])


def test_sample_interpolants_rejects_short_curves_and_repeated_points():
    with pytest.raises(InputError, match="4 points"):
        sample_interpolants([wavy_polyline(3, 3, 0)], (10,))
    repeated = wavy_polyline(10, 3, 1)
    repeated[5] = repeated[4]
    with pytest.raises(InputError, match="repeated consecutive points"):
        sample_interpolants([wavy_polyline(10, 3, 2), repeated], (10,))


# ---------------------------------------------------------------- is_simple, folded_mask, coons


def simple_by_all_pairs(polygon):
    """Brute force: any two non-adjacent closed edges that cross properly."""
    count = len(polygon)

    def orient(a, b, c):
        return np.sign((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))

    for i in range(count):
        for j in range(i + 2, count):
            if i == 0 and j == count - 1:
                continue
            p, q, r, s = polygon[i], polygon[(i + 1) % count], polygon[j], polygon[(j + 1) % count]
            if orient(p, q, r) * orient(p, q, s) < 0 and orient(r, s, p) * orient(r, s, q) < 0:
                return False
    return True


def test_is_simple_agrees_with_all_pairs_on_random_polygons():
    disagreements, crossing = 0, 0
    for trial in range(400):
        count = int(RNG.integers(4, 30))
        if trial % 3 == 0:
            polygon = RNG.normal(size=(count, 2))
        elif trial % 3 == 1:  # star-shaped: simple
            angle = np.sort(RNG.uniform(0, 2 * np.pi, count))
            radius = 1 + 0.5 * RNG.uniform(size=count)
            polygon = np.stack([radius * np.cos(angle), radius * np.sin(angle)], axis=1)
        else:  # on a half-unit lattice: touching and collinear edges
            polygon = np.round(RNG.normal(size=(count, 2)) * 2) / 2
        expected = simple_by_all_pairs(polygon)
        crossing += not expected
        disagreements += grids.is_simple(polygon) != expected
    assert disagreements == 0 and 50 < crossing < 400


def test_is_simple_on_a_figure_eight_and_a_notched_ring():
    t = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    eight = t + 0.01  # the crossing falls inside two edges, not on a vertex
    assert not grids.is_simple(np.stack([np.sin(eight), np.sin(eight) * np.cos(eight)], axis=1))
    notched = np.stack([np.cos(t) * (1 - 0.9 * np.exp(-(((t - np.pi) / 0.05) ** 2))), np.sin(t)], axis=1)
    assert grids.is_simple(notched)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_folded_mask_counts_corner_cross_products_written_out(sign):
    grid = np.stack(np.meshgrid(np.arange(12.0), np.arange(9.0), indexing="ij"), axis=-1)
    grid = grid + RNG.normal(scale=0.45, size=grid.shape)  # some cells fold
    if sign < 0:
        grid = grid[:, ::-1]
    a, b, c, d = grid[:-1, :-1], grid[1:, :-1], grid[1:, 1:], grid[:-1, 1:]

    def cross(e, f):
        return e[..., 0] * f[..., 1] - e[..., 1] * f[..., 0]

    corners = [cross(b - a, d - a), cross(b - a, c - b), cross(c - d, c - b), cross(c - d, d - a)]
    expected = np.sum([sign * k > 0 for k in corners], axis=0) < 3
    assert grids.orientation(grid) == sign
    np.testing.assert_array_equal(grids.folded_mask(grid, sign), expected)
    assert 0 < grids.folded_cells(grid) == np.count_nonzero(expected)


def test_coons_equals_the_blending_formula_point_by_point():
    c0, c1 = RNG.normal(size=(17, 3)), RNG.normal(size=(17, 3))
    d0, d1 = RNG.normal(size=(11, 3)), RNG.normal(size=(11, 3))
    d0[0], d0[-1], d1[0], d1[-1] = c0[0], c1[0], c0[-1], c1[-1]
    grid = grids.coons(c0, c1, d0, d1)
    for i, u in enumerate(np.linspace(0, 1, 17)):
        for j, v in enumerate(np.linspace(0, 1, 11)):
            bilinear = (1 - u) * (1 - v) * c0[0] + u * (1 - v) * c0[-1] + (1 - u) * v * c1[0] + u * v * c1[-1]
            expected = (1 - v) * c0[i] + v * c1[i] + (1 - u) * d0[j] + u * d1[j] - bilinear
            np.testing.assert_allclose(grid[i, j], expected, atol=1e-12)
    np.testing.assert_array_equal(grid[:, 0], c0)
    np.testing.assert_array_equal(grid[0, :], d0)


# ---------------------------------------------------------------- repair and windows


def test_repair_folds_unfolds_pushed_vertices_and_keeps_boundary_and_height():
    u, v = np.meshgrid(np.linspace(0, 40, 15), np.linspace(0, 30, 12), indexing="ij")
    grid = np.stack([u, v, 0.1 * u * v], axis=-1)
    folded = grid.copy()
    folded[5, 5, :2] = grid[7, 6, :2] + 0.5  # pushed over two of its neighbours
    folded[10, 3, :2] = grid[10, 1, :2] + (0.3, -0.2)  # next to the boundary
    assert grids.folded_cells(folded) > 0
    repaired = grids.repair_folds(folded)
    assert grids.folded_cells(repaired) == 0
    inside = (slice(1, -1), slice(1, -1))
    boundary = np.ones(grid.shape[:2], dtype=bool)
    boundary[inside] = False
    np.testing.assert_array_equal(repaired[boundary], folded[boundary])
    np.testing.assert_array_equal(repaired[..., 2], folded[..., 2])


def test_untangle_solves_the_folds_of_a_dented_domain_in_windows():
    shape = (50, 50)
    start = grids.coons(*dented_boundary(shape))
    assert grids.folded_cells(start) > 0
    solved = grids.untangle(lambda grid_shape: dented_boundary(grid_shape), shape, start=start)
    assert grids.folded_cells(solved) == 0
    for mine, theirs in zip(grids.ring(solved), grids.ring(start)):
        np.testing.assert_array_equal(mine, theirs)


# ---------------------------------------------------------------- fit and mesh


def test_fit_bezier_equals_the_kronecker_least_squares():
    u, v = np.linspace(0, 1, 23) ** 1.2, np.linspace(0, 1, 17)
    points = np.stack(np.meshgrid(u, v, indexing="ij"), axis=-1)
    points = np.concatenate(
        [60 * points, 5 * np.sin(3 * points[..., :1]) * np.cos(2 * points[..., 1:])], axis=-1
    )
    fitted = fit_bezier(points, degree=(3, 2), params=(u, v))
    system = np.kron(bernstein_matrix(u, 3), bernstein_matrix(v, 2))  # (23 * 17, 4 * 3)
    expected = np.linalg.lstsq(system, points.reshape(-1, 3), rcond=None)[0].reshape(4, 3, 3)
    np.testing.assert_allclose(fitted.control_points, expected, atol=1e-10)
    residual = np.linalg.norm(system @ expected.reshape(-1, 3) - points.reshape(-1, 3), axis=1)
    assert fitted.fit_max_mm == pytest.approx(residual.max(), rel=1e-9)
    assert fitted.fit_rms_mm == pytest.approx(np.sqrt(np.mean(residual**2)), rel=1e-9)


def test_full_rank_pinv_rejects_rank_deficient_bases():
    with pytest.raises(InputError, match="rank-deficient"):
        full_rank_pinv(bernstein_matrix(np.full(5, 0.5), 3))  # one distinct parameter


@pytest.mark.parametrize("degree", [(3, 3), (2, 4), (1, 1), (5, 2)])
def test_bezier_mesh_points_equal_geomdl_and_normals_the_surface_derivatives(degree):
    control = RNG.normal(scale=30.0, size=(degree[0] + 1, degree[1] + 1, 3))
    control[..., 2] *= 0.2
    surface = BezierSurface(control)
    mesh = surface.mesh((31, 23))
    u, v = np.linspace(0, 1, 31), np.linspace(0, 1, 23)
    twin = GeomdlBSpline.Surface()
    twin.degree_u, twin.degree_v = degree
    twin.ctrlpts_size_u, twin.ctrlpts_size_v = control.shape[:2]
    twin.ctrlpts = control.reshape(-1, 3).tolist()
    twin.knotvector_u, twin.knotvector_v = (k.tolist() for k in surface.knots)
    expected = np.array(twin.evaluate_list([(a, b) for a in u for b in v]))
    np.testing.assert_allclose(points_of(mesh), expected, atol=1e-9)
    normals = vtk_to_numpy(mesh.GetPointData().GetNormals()).reshape(31, 23, 3)
    analytic = surface.normals(u, v, grid=True)
    np.testing.assert_allclose(normals[1:-1, 1:-1], analytic[1:-1, 1:-1], atol=2e-6)


def test_bspline_mesh_normals_equal_the_surface_derivatives():
    knots = np.array([0, 0, 0, 0, 0.4, 1, 1, 1, 1.0])
    surface = BSplineSurface(RNG.normal(scale=30.0, size=(5, 5, 3)), knots, knots)
    mesh = surface.mesh((20, 25))
    u, v = np.linspace(0, 1, 20), np.linspace(0, 1, 25)
    np.testing.assert_allclose(points_of(mesh), surface.evaluate(u, v, grid=True).reshape(-1, 3), atol=1e-9)
    normals = vtk_to_numpy(mesh.GetPointData().GetNormals()).reshape(20, 25, 3)
    np.testing.assert_allclose(normals[1:-1, 1:-1], surface.normals(u, v, grid=True)[1:-1, 1:-1], atol=2e-6)


def test_meshes_of_one_resolution_share_cells_but_not_geometry():
    first = BezierSurface(RNG.normal(size=(4, 4, 3)))
    second = first.with_control_point(1, 1, (5.0, 5.0, 5.0))
    a, b = first.mesh((12, 9)), second.mesh((12, 9))
    assert a.GetPolys() is b.GetPolys()
    assert a.GetPointData().GetTCoords() is b.GetPointData().GetTCoords()
    before = points_of(a).copy()
    second.mesh((12, 9), into=b)
    np.testing.assert_array_equal(points_of(a), before)
    assert not np.array_equal(points_of(a), points_of(b))
    np.testing.assert_array_equal(points_of(b), points_of(second.mesh((12, 9))))
