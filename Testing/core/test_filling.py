"""Contour filling: B-spline boundary curves, Coons grids, sphere conforming, untangling, errors."""

from __future__ import annotations

import logging
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from liverplan.errors import InputError
from liverplan.kernels.bspline import averaging_knots
from liverplan.stages.filling import FilledGrid, Sphere, bspline_curve, fill_contour
from liverplan.stages.surface import fit_bezier

RNG_SEED = 20240611


def rotation(axis, angle) -> np.ndarray:
    """Rodrigues rotation matrix (an arbitrary, non-axis-aligned frame for the tests)."""
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


TILT = rotation((0.3, -0.5, 0.8), 0.7)
OFFSET = np.array([-40.0, 120.0, -300.0])


def planar_contour(radius_of_angle, count=100, *, equidistant=True):
    """Closed contour r(theta) in a tilted plane, resampled equidistant in arc length."""
    theta = np.linspace(0.0, 2 * np.pi, 4000, endpoint=False)
    r = radius_of_angle(theta)
    dense = np.c_[r * np.cos(theta), r * np.sin(theta), np.zeros_like(theta)]
    if equidistant:
        closed = np.vstack([dense, dense[:1]])
        s = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(closed, axis=0), axis=1))])
        targets = np.linspace(0, s[-1], count, endpoint=False)
        flat = np.stack([np.interp(targets, s, closed[:, k]) for k in range(3)], axis=1)
    else:
        flat = dense[:: len(dense) // count][:count]
    return flat @ TILT.T + OFFSET


def ellipse(count=100):
    return planar_contour(lambda t: 60.0 * 35.0 / np.hypot(35.0 * np.cos(t), 60.0 * np.sin(t)), count)


def kidney_radius(t):
    dent = np.exp(-((np.angle(np.exp(1j * (t - np.pi / 2))) / 0.5) ** 2))
    return 50.0 * (1.0 + 0.3 * np.cos(2 * t) - 0.45 * dent)


def kidney(count=100):
    """A non-convex planar contour (an elongated shape dented on one side): its Coons patch folds."""
    return planar_contour(kidney_radius, count)


def smallest_curvature_radius(radius_of_angle) -> float:
    """Smallest radius of curvature of the polar curve r(theta), by finite differences."""
    theta = np.linspace(0, 2 * np.pi, 20000, endpoint=False)
    h = theta[1]
    r = radius_of_angle(theta)
    r1 = (np.roll(r, -1) - np.roll(r, 1)) / (2 * h)
    r2 = (np.roll(r, -1) - 2 * r + np.roll(r, 1)) / h**2
    curvature = np.abs(r**2 + 2 * r1**2 - r * r2) / (r**2 + r1**2) ** 1.5
    return float(1.0 / curvature.max())


def cap_contour(center, radius, axis, half_angle, count=100, wobble=0.0):
    """Closed contour on a sphere around a cap axis (polar angle wobbling with the azimuth)."""
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    e1 = np.cross(axis, [0.2, 0.7, 0.1])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    phi = np.linspace(0, 2 * np.pi, count, endpoint=False)
    polar = half_angle * (1.0 + wobble * np.cos(3 * phi))
    directions = np.cos(polar)[:, None] * axis + np.sin(polar)[:, None] * (
        np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2
    )
    return np.asarray(center) + radius * directions


def distance_to_polyline(points, polyline) -> np.ndarray:
    """Distance of each point to the closed polyline (exact point-segment distances)."""
    a = polyline
    b = np.roll(polyline, -1, axis=0)
    ab = b - a
    t = np.clip(np.einsum("pk,sk->ps", points, ab) - np.einsum("sk,sk->s", a, ab), 0, None)
    t = np.minimum(t / np.einsum("sk,sk->s", ab, ab), 1.0)
    closest = a[None] + t[..., None] * ab[None]
    return np.linalg.norm(points[:, None] - closest, axis=2).min(axis=1)


def plane_residual(points, reference) -> float:
    """Largest distance of points to the plane through the reference contour (SVD fit)."""
    centre = reference.mean(axis=0)
    normal = np.linalg.svd(reference - centre)[2][2]
    return float(np.abs((points.reshape(-1, 3) - centre) @ normal).max())


def cells_fold_free(points2d) -> bool:
    """Independent fold check of a planar grid (n1, n2, 2).

    Every cell must be a simple quadrilateral oriented like the boundary: at least three
    of its four corner cross products share the boundary's sign, so triangulating it
    through its reflex corner (if any) gives only positive triangles; with a simple
    boundary polygon (checked too) the grid is then an embedding.
    """
    boundary = np.concatenate([points2d[:-1, 0], points2d[-1, :-1], points2d[:0:-1, -1], points2d[0, :0:-1]])
    x, y = boundary[:, 0], boundary[:, 1]
    orientation = np.sign(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))
    a, b = points2d[:-1, :-1], points2d[1:, :-1]
    c, d = points2d[1:, 1:], points2d[:-1, 1:]

    def cross(p, q, r):
        return (q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1]) - (q[..., 1] - p[..., 1]) * (
            r[..., 0] - p[..., 0]
        )

    corners = np.stack([cross(a, b, d), cross(b, c, a), cross(c, d, b), cross(d, a, c)])
    good_cells = np.sum(orientation * corners > 0, axis=0) >= 3
    return bool(good_cells.all()) and polygon_is_simple(boundary)


def polygon_is_simple(polygon) -> bool:
    """No two non-adjacent edges cross (every pair of edges tested)."""
    n = len(polygon)
    i, j = np.triu_indices(n, k=2)
    keep = ~((i == 0) & (j == n - 1))
    i, j = i[keep], j[keep]
    p, q = polygon[i], polygon[(i + 1) % n]
    r, s = polygon[j], polygon[(j + 1) % n]

    def side(a, b, c):
        return (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])

    crossing = (side(p, q, r) * side(p, q, s) < 0) & (side(r, s, p) * side(r, s, q) < 0)
    return not crossing.any()


def in_plane(points, reference):
    """2D coordinates of points in the mean plane of the reference contour.

    The plane's normal is the contour's vector area ``sum p_k x p_(k+1) / 2`` (the plane
    fill_contour's documentation names), its origin the contour's centroid.
    """
    centre = reference.mean(axis=0)
    offsets = reference - centre
    normal = 0.5 * np.cross(offsets, np.roll(offsets, -1, axis=0)).sum(axis=0)
    normal /= np.linalg.norm(normal)
    e1 = np.cross(normal, [0.6, -0.3, 0.74])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(normal, e1)
    return np.stack([(points - centre) @ e1, (points - centre) @ e2], axis=-1)


# ---------------------------------------------------------------- bspline_curve


def test_bspline_curve_interpolates_at_chord_length_parameters():
    rng = np.random.default_rng(RNG_SEED)
    points = np.cumsum(rng.normal(size=(12, 3)), axis=0) * 10
    chords = np.linalg.norm(np.diff(points, axis=0), axis=1)
    params = np.concatenate([[0], np.cumsum(chords)]) / chords.sum()
    curve = bspline_curve(points)
    np.testing.assert_allclose(curve(params), points, atol=1e-10)
    assert curve.k == 3


def test_bspline_curve_uses_de_boor_knot_averaging():
    points = np.array([[0, 0, 0], [1, 0, 0], [3, 0, 0], [6, 0, 0], [8, 0, 0], [10, 0, 0]], float)
    # chord-length parameters 0, .1, .3, .6, .8, 1; averaging knots (NURBS Book eq. 9.8):
    # u4 = (.1 + .3 + .6) / 3, u5 = (.3 + .6 + .8) / 3.
    expected = [0, 0, 0, 0, 1.0 / 3, 1.7 / 3, 1, 1, 1, 1]
    np.testing.assert_allclose(bspline_curve(points).t, expected, atol=1e-15)
    np.testing.assert_allclose(averaging_knots([0, 0.1, 0.3, 0.6, 0.8, 1], 3), expected, atol=1e-15)


def test_bspline_curve_reproduces_a_straight_line():
    # Linear functions lie in the spline space and chord length is exact on a line.
    rng = np.random.default_rng(RNG_SEED)
    steps = np.sort(rng.uniform(0, 1, 9))
    start, direction = np.array([5.0, -2.0, 7.0]), np.array([0.3, 0.4, -0.2])
    points = start + np.concatenate([[0], steps, [1.3]])[:, None] * direction * 100
    curve = bspline_curve(points)
    t = np.linspace(0, 1, 57)
    np.testing.assert_allclose(curve(t), points[0] + t[:, None] * (points[-1] - points[0]), atol=1e-10)


def test_closed_bspline_curve_is_periodic_and_smooth():
    contour = ellipse(40)
    curve = bspline_curve(contour, closed=True)
    closed = np.vstack([contour, contour[:1]])
    chords = np.linalg.norm(np.diff(closed, axis=0), axis=1)
    params = np.concatenate([[0], np.cumsum(chords)])[:-1] / chords.sum()
    np.testing.assert_allclose(curve(params), contour, atol=1e-10)
    for order in (0, 1, 2):
        np.testing.assert_allclose(curve(0.0, nu=order), curve(1.0, nu=order), atol=1e-8)
    np.testing.assert_allclose(curve(0.37), curve(1.37), atol=1e-10)


@pytest.mark.parametrize(
    "points, message",
    [
        (np.zeros((3, 3)) + np.arange(3)[:, None], "at least 4"),
        (np.array([[0, 0, 0], [1, 0, 0], [1, 0, 0], [2, 1, 0], [3, 0, 0]], float), "repeated"),
        (np.array([[0, 0, 0], [1, np.nan, 0], [2, 0, 0], [3, 0, 0]], float), "NaN"),
    ],
)
def test_bspline_curve_rejects_bad_points(points, message):
    with pytest.raises(InputError, match=message):
        bspline_curve(points)


# ---------------------------------------------------------------- fill_contour: geometry


def test_planar_contour_gives_planar_grid_with_boundary_on_contour():
    contour = ellipse()
    grid = fill_contour(contour, shape=(50, 40))
    assert isinstance(grid, FilledGrid)
    assert grid.points.shape == (50, 40, 3) and grid.shape == (50, 40)
    np.testing.assert_array_equal(grid.u, np.linspace(0, 1, 50))
    np.testing.assert_array_equal(grid.v, np.linspace(0, 1, 40))
    assert plane_residual(grid.points, contour) < 1e-9
    # Corners are contour points, bit for bit.
    corners = grid.points[[0, -1, -1, 0], [0, 0, -1, -1]]
    np.testing.assert_array_equal(corners, contour[list(grid.corner_indices)])
    # The boundary lies between the contour's chords and the ellipse it samples: within
    # the chord sagitta of the polyline (about 0.03 mm here).
    distance = distance_to_polyline(grid.boundary(), contour)
    spacing = np.linalg.norm(np.diff(contour, axis=0), axis=1).max()
    sagitta = spacing**2 / (8 * 35.0**2 / 60.0)  # curvature radius at the ellipse's sharp end
    assert distance.max() <= sagitta
    assert not grid.untangled and grid.folded_cells == 0


def test_boundary_arcs_have_balanced_arc_length():
    contour = ellipse()
    grid = fill_contour(contour)
    steps = np.linalg.norm(np.diff(contour, axis=0, append=contour[:1]), axis=1)
    corners = sorted(grid.corner_indices)
    lengths = [steps[a:b].sum() for a, b in zip(corners, corners[1:])]
    lengths.append(steps.sum() - sum(lengths))
    assert np.ptp(lengths) <= 2 * steps.max()


def test_grid_does_not_depend_on_where_the_contour_starts():
    contour = ellipse(96) + np.random.default_rng(RNG_SEED).normal(0, 0.05, (96, 3))
    grid = fill_contour(contour)
    shifted = fill_contour(np.roll(contour, 37, axis=0))
    np.testing.assert_allclose(shifted.points, grid.points, atol=1e-9)


def test_grid_normal_follows_the_contour_by_the_right_hand_rule():
    contour = ellipse()
    normal = TILT @ np.array([0.0, 0.0, 1.0])  # the ellipse runs counter-clockwise about it
    for points in (contour, contour[::-1]):
        g = fill_contour(points).points
        cells = np.cross(g[1:, 1:] - g[:-1, :-1], g[:-1, 1:] - g[1:, :-1])
        expected = 1.0 if points is contour else -1.0
        assert np.all(expected * (cells @ normal) > 0)


def test_coons_patch_of_a_convex_contour_is_kept_as_is():
    # A circle: the four arcs are quarter circles; the Coons patch is fold-free, not
    # untangled, and symmetric under the quarter turn that maps the arcs onto each other.
    circle = planar_contour(lambda t: 40.0 + 0 * t, 100)
    grid = fill_contour(circle, shape=(31, 31))
    assert not grid.untangled and grid.folded_cells == 0
    flat = in_plane(grid.points, circle)
    centre = flat[15, 15]
    radii = np.linalg.norm(flat - centre, axis=-1)
    np.testing.assert_allclose(radii, np.rot90(radii), atol=1e-3)


def test_non_convex_planar_contour_is_untangled_and_stays_planar():
    contour = kidney()
    grid = fill_contour(contour)
    assert grid.untangled and grid.folded_cells == 0
    assert cells_fold_free(in_plane(grid.points, contour))
    assert plane_residual(grid.points, contour) < 1e-9
    spacing = np.linalg.norm(np.diff(contour, axis=0), axis=1).max()
    sagitta = spacing**2 / (8 * smallest_curvature_radius(kidney_radius))
    assert distance_to_polyline(grid.boundary(), contour).max() <= 1.1 * sagitta


def test_untangling_is_needed_for_the_non_convex_contour():
    # The oracle for the previous test: a plain Coons patch of the same boundary folds.
    from liverplan import grids

    grid = fill_contour(kidney())
    flat = in_plane(grid.points, kidney())
    boundary = (flat[:, 0], flat[:, -1], flat[0, :], flat[-1, :])
    assert not cells_fold_free(grids.coons(*boundary))


@settings(max_examples=25, deadline=None)
@given(
    amplitudes=st.lists(st.floats(-0.25, 0.25), min_size=3, max_size=3),
    count=st.integers(8, 120),
    shape=st.tuples(st.integers(2, 40), st.integers(2, 40)),
)
def test_planarity_and_exact_corners_hold_for_any_star_contour(amplitudes, count, shape):
    a2, a3, a5 = amplitudes
    contour = planar_contour(
        lambda t: 30.0 * (1 + a2 * np.cos(2 * t) + a3 * np.sin(3 * t) + a5 * np.cos(5 * t + 1)), count
    )
    grid = fill_contour(contour, shape=shape)
    assert plane_residual(grid.points, contour) < 1e-9
    corners = grid.points[[0, -1, -1, 0], [0, 0, -1, -1]]
    np.testing.assert_array_equal(corners, contour[list(grid.corner_indices)])


# ---------------------------------------------------------------- conform=Sphere


def test_sphere_cap_contour_gives_grid_on_the_sphere():
    center, radius = np.array([10.0, -20.0, 30.0]), 80.0
    contour = cap_contour(center, radius, (0.2, 0.3, 1.0), np.radians(35), wobble=0.15)
    grid = fill_contour(contour, conform=Sphere(tuple(center), radius))
    distance = np.linalg.norm(grid.points - center, axis=-1)
    assert np.abs(distance - radius).max() < 1e-9
    # The boundary stays on the contour: between its chords and the sphere (sagitta bound).
    spacing = np.linalg.norm(np.diff(contour, axis=0), axis=1).max()
    assert distance_to_polyline(grid.boundary(), contour).max() < spacing**2 / (8 * 10.0)
    assert grid.folded_cells == 0


def test_bezier_fitted_to_a_spherical_grid_stays_near_the_sphere():
    center, radius = np.array([0.0, 0.0, 0.0]), 100.0
    contour = cap_contour(center, radius, (0, 0, 1), np.radians(30))
    grid = fill_contour(contour, conform=Sphere(tuple(center), radius))
    surface = fit_bezier(grid)
    t = np.linspace(0, 1, 101)
    deviation = np.abs(np.linalg.norm(surface.evaluate(t, t, grid=True), axis=-1) - radius)
    # Measured 0.58 mm (rms of the fit 0.27 mm) for this 60-degree cap of 100 mm radius
    # (docs/algorithms.md): a 4 x 4 net on a disc-like domain. The tolerance is 1 % of
    # the radius, and the deviation is the fit's own residual (the grid is on the sphere).
    assert deviation.max() < 0.01 * radius
    assert deviation.max() <= surface.fit_max_mm + 0.01
    assert surface.fit_rms_mm < 0.5


def test_contour_off_the_sphere_is_projected_onto_it():
    center, radius = np.array([5.0, 5.0, 5.0]), 60.0
    contour = cap_contour(center, radius, (1, 0, 0), np.radians(40))
    bumped = center + (contour - center) * (1 + 0.002 * np.sin(np.arange(len(contour))))[:, None]
    grid = fill_contour(bumped, conform=Sphere(tuple(center), radius))
    assert np.abs(np.linalg.norm(grid.points - center, axis=-1) - radius).max() < 1e-9


# ---------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    "contour, message",
    [
        (ellipse(7), "at least 8"),
        (np.repeat(ellipse(5), 2, axis=0), "at least 8 distinct points"),
        (np.linspace(0, 1, 20)[:, None] * [[1.0, 2.0, 3.0]], "collinear"),
        (np.where(np.arange(100)[:, None] == 3, np.nan, ellipse()), "NaN"),
        (np.zeros((20, 3)), "coincide"),
        (np.ones((20, 2)), "shape"),
    ],
)
def test_fill_contour_rejects_bad_contours(contour, message):
    with pytest.raises(InputError, match=message):
        fill_contour(contour)


def test_fill_contour_rejects_a_figure_eight():
    t = np.linspace(0, 2 * np.pi, 80, endpoint=False)
    eight = np.c_[np.sin(t), np.sin(t) * np.cos(t), np.zeros_like(t)] * 50
    with pytest.raises(InputError, match="encloses no area"):
        fill_contour(eight)


@pytest.mark.parametrize("shape", [(1, 10), (10, 0), (2.5, 10), "ab", None])
def test_fill_contour_rejects_bad_shapes(shape):
    with pytest.raises(InputError, match="shape"):
        fill_contour(ellipse(), shape=shape)


def test_fill_contour_rejects_bad_spheres():
    with pytest.raises(InputError, match="radius"):
        Sphere((0, 0, 0), -1.0)
    with pytest.raises(InputError, match="center"):
        Sphere((0, 0), 1.0)
    with pytest.raises(InputError, match="Sphere"):
        fill_contour(ellipse(), conform=((0, 0, 0), 10.0))
    great_circle = cap_contour((0, 0, 0), 50.0, (0, 0, 1), np.pi / 2)
    with pytest.raises(InputError, match="great circle"):
        fill_contour(great_circle, conform=Sphere((0, 0, 0), 50.0))


def test_repeated_closing_point_is_accepted():
    contour = ellipse()
    grid = fill_contour(np.vstack([contour, contour[:1]]))
    np.testing.assert_allclose(grid.points, fill_contour(contour).points, atol=1e-12)


def test_filled_grid_is_read_only_and_array_like():
    grid = fill_contour(ellipse(), shape=(6, 7))
    assert np.asarray(grid).shape == (6, 7, 3)
    with pytest.raises(ValueError):
        grid.points[0, 0, 0] = 1.0
    with pytest.raises(InputError):
        FilledGrid(np.zeros((3, 4, 3)), np.linspace(0, 1, 4), np.linspace(0, 1, 4))


# ---------------------------------------------------------------- real liver contours


def sphere_placements(liver, tumour):
    """The paper's initial reference points, then the external point moved and the radius changed."""
    contour = pytest.importorskip("liverplan.stages.contour", reason="liverplan.stages.contour is not available yet")
    p_internal, p_external = contour.initial_reference_points(liver, [tumour])
    yield p_internal, p_external
    for shift in ((20, 0, 0), (0, 20, 0), (0, -20, 0), (0, 0, 20), (0, 0, -20)):
        yield p_internal, p_external + np.array(shift, float)
    direction = (p_internal - p_external) / np.linalg.norm(p_internal - p_external)
    for change_mm in (-15.0, 15.0):
        yield p_internal + change_mm * direction, p_external


@pytest.mark.data
def test_filling_never_folds_on_real_liver_contours(case_a_dir, caplog):
    contour = pytest.importorskip("liverplan.stages.contour", reason="liverplan.stages.contour is not available yet")
    efa = pytest.importorskip("liverplan.kernels.efa", reason="liverplan.kernels.efa is not available yet")
    import vtk

    def read(name):
        reader = vtk.vtkPolyDataReader()
        reader.SetFileName(str(case_a_dir / name))
        reader.Update()
        return reader.GetOutput()

    liver, tumour = read("liver.vtk"), read("liver_tumours.vtk")
    checked = 0
    for p_internal, p_external in sphere_placements(liver, tumour):
        loop = contour.spherical_contour(liver, p_internal, p_external)
        smooth = efa.smooth_contour(loop.points, n_points=100)
        radius = float(np.linalg.norm(p_internal - p_external))
        for conform in (None, Sphere(tuple(p_external), radius)):
            with caplog.at_level(logging.WARNING, logger="liverplan.stages.filling"):
                grid = fill_contour(smooth, conform=conform)
            assert grid.folded_cells == 0, (p_internal, p_external, conform)
            if conform is None:
                flat = in_plane(grid.points, smooth)
            else:
                # Gnomonic projection from the sphere's centre: an independent chart,
                # injective on the cap, in which the grid must be an embedding too.
                offsets = grid.points - p_external
                axis = offsets.reshape(-1, 3).mean(axis=0)
                axis /= np.linalg.norm(axis)
                e1 = np.cross(axis, [0.3, 0.5, 0.8])
                e1 /= np.linalg.norm(e1)
                e2 = np.cross(axis, e1)
                height = offsets @ axis
                assert height.min() > 0
                flat = np.stack([offsets @ e1 / height, offsets @ e2 / height], axis=-1)
                assert np.abs(np.linalg.norm(offsets, axis=-1) - radius).max() < 1e-9
            assert cells_fold_free(flat), (p_internal, p_external, conform)
            checked += 1
    assert checked == 16
    assert "folded cells" not in caplog.text


def gnomonic(points, sphere):
    """Gnomonic chart (n1, n2, 2) of grid points on a sphere, from its centre: injective on a cap."""
    offsets = points - np.asarray(sphere.center)
    axis = offsets.reshape(-1, 3).mean(axis=0)
    axis /= np.linalg.norm(axis)
    e1 = np.cross(axis, [0.3, 0.5, 0.8])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    height = offsets @ axis
    assert height.min() > 0
    return np.stack([offsets @ e1 / height, offsets @ e2 / height], axis=-1)


@pytest.mark.data
@pytest.mark.slow
def test_filling_never_folds_on_random_real_cuts_and_keeps_its_guarantees(case_a, caplog):
    # The 24 cuts of the filling benchmark, in both charts: nearly all fold as Coons
    # patches (non-convex charts, slit-like notches), so every stage of the untangling
    # runs here. Checked independently: no folded cell in a chart the filling does not
    # use, boundary on the contour, planar or spherical as the chart says.
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
    import bench_filling

    untangled = 0
    for smooth, sphere in bench_filling.real_contours(case_a)[::2]:  # (contour, its sphere), then (contour, None)
        spacing = np.linalg.norm(np.diff(smooth, axis=0), axis=1).max()
        for conform in (None, sphere):
            with caplog.at_level(logging.WARNING, logger="liverplan.stages.filling"):
                grid = fill_contour(smooth, conform=conform)
            untangled += grid.untangled
            assert grid.folded_cells == 0
            if conform is None:
                assert cells_fold_free(in_plane(grid.points, smooth))
            else:
                assert (
                    np.abs(np.linalg.norm(grid.points - sphere.center, axis=-1) - sphere.radius).max() < 1e-9
                )
                assert cells_fold_free(gnomonic(grid.points, sphere))
            # The boundary runs along the contour: the interpolating arcs bulge between
            # its points (measured up to 0.44 mm at a 4.2 mm spacing, at a tight notch).
            assert distance_to_polyline(grid.boundary(), smooth).max() < 0.25 * spacing
            corners = grid.points[[0, -1, -1, 0], [0, 0, -1, -1]]
            if conform is None:
                np.testing.assert_array_equal(corners, smooth[list(grid.corner_indices)])
    assert untangled >= 40  # the oracle: these contours do exercise the untangling
    assert "folded cells" not in caplog.text


def test_untangled_planar_contour_stays_exactly_planar_with_the_same_boundary_as_its_coons_patch():
    # The untangling moves interior points only: the boundary of the untangled grid is
    # the boundary of the (folded) Coons patch of the same arcs, point for point.
    from liverplan import grids

    contour = kidney()
    grid = fill_contour(contour, shape=(50, 50))
    assert grid.untangled
    assert plane_residual(grid.points, contour) < 1e-9
    flat = in_plane(grid.points, contour)
    ring = grids.ring(flat)
    coons = grids.coons(flat[:, 0], flat[:, -1], flat[0, :], flat[-1, :])
    np.testing.assert_array_equal(grids.ring(coons), ring)
    assert not cells_fold_free(coons) and cells_fold_free(flat)
