"""Bezier, B-spline and NURBS surfaces: exact fits, evaluation against oracles, meshes, edits."""

from __future__ import annotations

import json
from math import comb

import numpy as np
import pytest
from geomdl import NURBS as GeomdlNURBS
from geomdl import BSpline as GeomdlBSpline
from scipy.interpolate import NdBSpline
from vtk.util.numpy_support import vtk_to_numpy

from liverplan.errors import InputError
from liverplan.kernels.bspline import approximation_knots, basis_matrix, bernstein_matrix
from liverplan.kernels.geometry import edge_counts, points_of, triangles_of
from liverplan.stages.filling import FilledGrid, Sphere, fill_contour
from liverplan.stages.surface import BezierSurface, BSplineSurface, fit_bezier, fit_bspline, surface_from_dict

RNG_SEED = 7


def random_net(shape, seed=RNG_SEED, scale=50.0):
    """A random control net around a curved sheet (coordinates in mm)."""
    rng = np.random.default_rng(seed)
    i, j = np.meshgrid(np.linspace(0, 1, shape[0]), np.linspace(0, 1, shape[1]), indexing="ij")
    sheet = np.stack([i * 100, j * 80, 20 * np.sin(3 * i) * np.cos(2 * j)], axis=-1)
    return sheet + rng.normal(0, scale * 0.1, sheet.shape) + np.array([-30.0, 200.0, -150.0])


def bezier_by_sums(control, u, v):
    """S(u, v) = sum_ij c_ij B_i^p(u) B_j^q(v), term by term (the definition)."""
    p, q = control.shape[0] - 1, control.shape[1] - 1
    total = np.zeros(3)
    for i in range(p + 1):
        for j in range(q + 1):
            bu = comb(p, i) * u**i * (1 - u) ** (p - i)
            bv = comb(q, j) * v**j * (1 - v) ** (q - j)
            total += control[i, j] * bu * bv
    return total


def geomdl_surface(control, knots_u, knots_v, degree, weights=None):
    surface = GeomdlNURBS.Surface() if weights is not None else GeomdlBSpline.Surface()
    surface.degree_u, surface.degree_v = degree
    surface.ctrlpts_size_u, surface.ctrlpts_size_v = control.shape[:2]
    surface.ctrlpts = control.reshape(-1, 3).tolist()
    if weights is not None:
        surface.weights = np.asarray(weights).reshape(-1).tolist()
    surface.knotvector_u = list(map(float, knots_u))
    surface.knotvector_v = list(map(float, knots_v))
    return surface


def sample_params(count, seed):
    rng = np.random.default_rng(seed)
    return np.concatenate([[0.0], np.sort(rng.uniform(0, 1, count - 2)), [1.0]])


# ---------------------------------------------------------------- bases


def test_bernstein_matrix_and_derivatives():
    t = np.linspace(0, 1, 13)
    for degree in (1, 2, 3, 5):
        basis = bernstein_matrix(t, degree)
        expected = np.array(
            [[comb(degree, i) * x**i * (1 - x) ** (degree - i) for i in range(degree + 1)] for x in t]
        )
        np.testing.assert_allclose(basis, expected, atol=1e-15)
        np.testing.assert_allclose(basis.sum(axis=1), 1.0, atol=1e-14)
        h = 1e-6
        inner = np.linspace(0.1, 0.9, 7)
        numeric = (bernstein_matrix(inner + h, degree) - bernstein_matrix(inner - h, degree)) / (2 * h)
        np.testing.assert_allclose(bernstein_matrix(inner, degree, derivative=1), numeric, atol=1e-7)


def test_approximation_knots_follow_the_nurbs_book():
    # m + 1 = 10 parameters, n + 1 = 6 control points, p = 3: d = 10 / 3;
    # j = 1: i = 3, alpha = 1/3, u4 = 2/3 t2 + 1/3 t3 = 7/27; j = 2: i = 6, alpha = 2/3, u5 = 17/27.
    knots = approximation_knots(np.linspace(0, 1, 10), 6, 3)
    np.testing.assert_allclose(knots, [0, 0, 0, 0, 7 / 27, 17 / 27, 1, 1, 1, 1], atol=1e-15)


def test_bspline_basis_is_a_partition_of_unity_matching_scipy():
    knots = np.array([0, 0, 0, 0, 0.2, 0.5, 0.5, 0.8, 1, 1, 1, 1])
    t = np.linspace(0, 1, 41)
    basis = basis_matrix(t, knots, 3)
    np.testing.assert_allclose(basis.sum(axis=1), 1.0, atol=1e-14)
    design = (
        __import__("scipy.interpolate", fromlist=["BSpline"]).BSpline.design_matrix(t, knots, 3).toarray()
    )
    np.testing.assert_allclose(basis, design, atol=1e-14)


# ---------------------------------------------------------------- exact reproduction


@pytest.mark.parametrize("degree", [(3, 3), (2, 4), (1, 1)])
def test_fit_bezier_reproduces_a_bezier_surface(degree):
    truth = BezierSurface(random_net((degree[0] + 1, degree[1] + 1)))
    u, v = sample_params(30, 1), sample_params(25, 2)
    grid = truth.evaluate(u, v, grid=True)
    fitted = fit_bezier(grid, degree=degree, params=(u, v))
    np.testing.assert_allclose(fitted.control_points, truth.control_points, atol=1e-9)
    assert fitted.fit_rms_mm < 1e-9 and fitted.fit_max_mm < 1e-9


def test_fit_bezier_uses_the_filled_grid_parameters_and_accepts_arrays():
    truth = BezierSurface(random_net((4, 4)))
    u, v = np.linspace(0, 1, 20) ** 1.3, np.linspace(0, 1, 15) ** 0.8
    filled = FilledGrid(truth.evaluate(u, v, grid=True), u, v)
    np.testing.assert_allclose(fit_bezier(filled).control_points, truth.control_points, atol=1e-9)
    # A plain array is fitted at uniform parameters: not the same surface here.
    plain = fit_bezier(np.asarray(filled))
    assert plain.fit_rms_mm > 1e-3
    np.testing.assert_allclose(
        fit_bezier(np.asarray(filled), params=(u, v)).control_points, truth.control_points, atol=1e-9
    )


def test_fit_bspline_reproduces_data_inside_the_spline_space():
    # The Splipy-style test: data sampled from a B-spline surface on the knots the fit
    # chooses for these parameters is reproduced exactly.
    u, v = sample_params(40, 3), sample_params(33, 4)
    knots_u, knots_v = approximation_knots(u, 7, 3), approximation_knots(v, 6, 2)
    control = random_net((7, 6), seed=11)
    truth = NdBSpline((knots_u, knots_v), control, (3, 2))
    uu, vv = np.meshgrid(u, v, indexing="ij")
    grid = truth(np.stack([uu, vv], axis=-1))
    fitted = fit_bspline(grid, n_control=(7, 6), degree=(3, 2), params=(u, v))
    np.testing.assert_allclose(fitted.knots_u, knots_u, atol=0)
    np.testing.assert_allclose(fitted.control_points, control, atol=1e-9)
    assert fitted.degree == (3, 2) and fitted.fit_max_mm < 1e-9


def test_fit_bspline_with_explicit_knots():
    knots_u = np.array([0, 0, 0, 0, 0.3, 0.35, 0.7, 1, 1, 1, 1])
    knots_v = np.array([0, 0, 0, 0.5, 1, 1, 1])
    control = random_net((7, 4), seed=12)
    truth = BSplineSurface(control, knots_u, knots_v)
    u, v = np.linspace(0, 1, 45), np.linspace(0, 1, 20)
    fitted = fit_bspline(
        truth.evaluate(u, v, grid=True), n_control=(7, 4), degree=(3, 2), knots=(knots_u, knots_v)
    )
    np.testing.assert_allclose(fitted.control_points, control, atol=1e-9)


@pytest.mark.parametrize("separable", [True, False])
def test_fit_nurbs_reproduces_rational_data(separable):
    rng = np.random.default_rng(5)
    weights = (
        np.outer(rng.uniform(0.5, 2, 6), rng.uniform(0.5, 2, 5)) if separable else rng.uniform(0.5, 2, (6, 5))
    )
    u, v = sample_params(30, 6), sample_params(28, 8)
    knots_u, knots_v = approximation_knots(u, 6, 3), approximation_knots(v, 5, 3)
    truth = BSplineSurface(random_net((6, 5), seed=13), knots_u, knots_v, weights)
    fitted = fit_bspline(truth.evaluate(u, v, grid=True), n_control=(6, 5), weights=weights, params=(u, v))
    np.testing.assert_allclose(fitted.control_points, truth.control_points, atol=1e-8)
    assert fitted.to_dict()["type"] == "nurbs"


def test_uniform_weights_nurbs_is_the_bspline_fit():
    grid = fill_contour(
        np.c_[np.cos(np.linspace(0, 6.2, 60)) * 40, np.sin(np.linspace(0, 6.2, 60)) * 30, np.zeros(60)]
    )
    plain, rational = fit_bspline(grid), fit_bspline(grid, weights=2.5)
    np.testing.assert_allclose(rational.control_points, plain.control_points, atol=1e-9)
    t = np.linspace(0, 1, 9)
    np.testing.assert_allclose(rational.evaluate(t, t, grid=True), plain.evaluate(t, t, grid=True), atol=1e-9)


# ---------------------------------------------------------------- evaluation oracles


def test_bezier_evaluation_equals_the_definition_and_geomdl():
    control = random_net((4, 5))
    surface = BezierSurface(control)
    rng = np.random.default_rng(3)
    uv = np.vstack([rng.uniform(0, 1, (40, 2)), [[0, 0], [1, 1], [0, 1], [1, 0]]])
    ours = surface.evaluate(uv[:, 0], uv[:, 1])
    by_sums = np.array([bezier_by_sums(control, a, b) for a, b in uv])
    np.testing.assert_allclose(ours, by_sums, atol=1e-10)
    reference = geomdl_surface(control, *surface.knots, surface.degree)
    np.testing.assert_allclose(ours, np.array(reference.evaluate_list(uv.tolist())), atol=1e-10)
    du, dv = surface.derivatives(uv[:, 0], uv[:, 1])
    for k, (a, b) in enumerate(uv[:10]):
        derivatives = reference.derivatives(a, b, order=1)
        np.testing.assert_allclose(du[k], derivatives[1][0], atol=1e-9)
        np.testing.assert_allclose(dv[k], derivatives[0][1], atol=1e-9)


@pytest.mark.parametrize("rational", [False, True])
def test_bspline_and_nurbs_evaluation_equal_geomdl(rational):
    knots_u = np.array([0, 0, 0, 0, 0.25, 0.6, 1, 1, 1, 1])
    knots_v = np.array([0, 0, 0, 0.4, 0.4, 1, 1, 1])
    control = random_net((6, 5), seed=21)
    weights = np.random.default_rng(2).uniform(0.3, 3, (6, 5)) if rational else None
    surface = BSplineSurface(control, knots_u, knots_v, weights)
    reference = geomdl_surface(control, knots_u, knots_v, (3, 2), weights)
    rng = np.random.default_rng(4)
    uv = np.vstack([rng.uniform(0, 1, (50, 2)), [[0, 0], [1, 1], [0.25, 0.4], [1, 0.4]]])
    np.testing.assert_allclose(
        surface.evaluate(uv[:, 0], uv[:, 1]), np.array(reference.evaluate_list(uv.tolist())), atol=1e-10
    )
    du, dv = surface.derivatives(uv[:, 0], uv[:, 1])
    for k, (a, b) in enumerate(uv[:12]):
        derivatives = reference.derivatives(a, b, order=1)
        np.testing.assert_allclose(du[k], derivatives[1][0], atol=1e-8)
        np.testing.assert_allclose(dv[k], derivatives[0][1], atol=1e-8)
    grid = surface.evaluate(uv[:7, 0], uv[:5, 1], grid=True)
    np.testing.assert_allclose(grid[3, 2], surface.evaluate(uv[3, 0], uv[2, 1]), atol=1e-12)


def test_rational_quadratic_reproduces_a_cylinder_exactly():
    # A quarter circle is a rational quadratic with weights (1, sqrt(2)/2, 1); extruded
    # along z it is a quarter cylinder: points at radius 30 mm, normals radial.
    radius, w = 30.0, np.sqrt(0.5)
    arc = np.array([[radius, 0, 0], [radius, radius, 0], [0, radius, 0]], float)
    control = np.stack([arc, arc + [0, 0, 50]], axis=1)
    weights = np.array([[1, 1], [w, w], [1, 1]])
    cylinder = BSplineSurface(control, [0, 0, 0, 1, 1, 1], [0, 0, 1, 1], weights)
    t = np.linspace(0, 1, 31)
    points = cylinder.evaluate(t, t, grid=True)
    np.testing.assert_allclose(np.hypot(points[..., 0], points[..., 1]), radius, atol=1e-12)
    normals = cylinder.normals(t, t, grid=True)
    radial = points.copy()
    radial[..., 2] = 0
    radial /= np.linalg.norm(radial, axis=-1, keepdims=True)
    # S_u runs counter-clockwise about z, S_v along +z: S_u x S_v points outwards.
    np.testing.assert_allclose(normals, radial, atol=1e-12)


def test_normals_at_a_collapsed_edge_come_from_just_inside():
    # A cone-like patch: the whole row u = 0 is the apex, where S_v = 0.
    control = random_net((4, 4), seed=31)
    control[0] = control[0].mean(axis=0)
    surface = BezierSurface(control)
    v = np.linspace(0, 1, 7)
    at_apex = surface.normals(np.zeros(7), v)
    assert np.all(np.isfinite(at_apex))
    np.testing.assert_allclose(at_apex, surface.normals(np.full(7, 1e-4), v), atol=1e-3)


def test_planar_contour_gives_a_planar_surface_and_mesh():
    theta = np.linspace(0, 2 * np.pi, 100, endpoint=False)
    flat = np.c_[45 * np.cos(theta), 25 * np.sin(theta) + 5 * np.cos(3 * theta), np.zeros(100)]
    frame = np.linalg.qr(np.random.default_rng(9).normal(size=(3, 3)))[0]
    contour = flat @ frame.T + [10, -50, 80]
    normal = frame[:, 2]
    for surface in (fit_bezier(fill_contour(contour)), fit_bspline(fill_contour(contour))):
        mesh_points = points_of(surface.mesh((60, 50)))
        assert np.abs((mesh_points - [10, -50, 80]) @ normal).max() < 1e-9
        normals = surface.normals(np.linspace(0, 1, 11), np.linspace(0, 1, 11), grid=True)
        np.testing.assert_allclose(np.abs(normals @ normal), 1.0, atol=1e-9)


# ---------------------------------------------------------------- mesh


def test_mesh_samples_the_surface_with_normals_and_texture_coordinates():
    surface = fit_bezier(
        fill_contour(
            np.c_[
                40 * np.cos(np.linspace(0, 6.2, 90)),
                30 * np.sin(np.linspace(0, 6.2, 90)),
                8 * np.cos(2 * np.linspace(0, 6.2, 90)),
            ]
        )
    )
    mesh = surface.mesh(resolution=(40, 30))
    points, triangles = points_of(mesh), triangles_of(mesh)
    assert points.shape == (1200, 3) and triangles.shape == (2 * 39 * 29, 3)
    u, v = np.linspace(0, 1, 40), np.linspace(0, 1, 30)
    np.testing.assert_allclose(points, surface.evaluate(u, v, grid=True).reshape(-1, 3), atol=1e-12)
    tcoords = vtk_to_numpy(mesh.GetPointData().GetTCoords())
    np.testing.assert_allclose(tcoords[31], [u[1], v[1]])
    np.testing.assert_allclose(tcoords[-1], [1, 1])
    normals = vtk_to_numpy(mesh.GetPointData().GetNormals()).astype(np.float64)
    assert tcoords.dtype == np.float32 and normals.shape == (1200, 3)
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-6)
    # Inside, the vertex normals are the analytic ones (to float32 rounding); on the
    # boundary ring (where the patch corners degenerate) they may be their cell's instead.
    analytic = surface.normals(u, v, grid=True).reshape(40, 30, 3)
    normals = normals.reshape(40, 30, 3)
    np.testing.assert_allclose(normals[1:-1, 1:-1], analytic[1:-1, 1:-1], atol=1e-6)
    assert np.count_nonzero(np.linalg.norm(normals - analytic, axis=-1) > 1e-6) <= 8
    normals = normals.reshape(-1, 3)
    # Triangles are wound along the normals of their vertices and form one open sheet
    # (next to the patch corners, where the surface turns fast, only on average).
    a, b, c = (points[triangles[:, k]] for k in range(3))
    face = np.cross(b - a, c - a)
    assert np.all(np.einsum("ij,ij->i", face, normals[triangles].mean(axis=1)) > 0)
    i, j = np.divmod(triangles, 30)
    inner_triangles = np.all((i > 0) & (i < 39) & (j > 0) & (j < 29), axis=1)
    for k in range(3):
        agree = np.einsum("ij,ij->i", face, normals[triangles[:, k]]) > 0
        assert np.all(agree[inner_triangles])
    counts = edge_counts(mesh)
    assert counts["non_manifold"] == 0 and counts["boundary"] == 2 * (39 + 29)


def test_mesh_into_updates_a_displayed_mesh_in_place():
    surface = BezierSurface(random_net((4, 4)))
    displayed = surface.mesh((30, 20))
    points_before = displayed.GetPoints().GetMTime()
    edited = surface.with_control_point(2, 1, (0.0, 0.0, 0.0))
    updated = edited.mesh((30, 20), into=displayed)
    assert updated is displayed
    assert displayed.GetPoints().GetMTime() > points_before
    fresh = edited.mesh((30, 20))
    np.testing.assert_array_equal(points_of(displayed), points_of(fresh))
    np.testing.assert_array_equal(
        vtk_to_numpy(displayed.GetPointData().GetNormals()), vtk_to_numpy(fresh.GetPointData().GetNormals())
    )
    with pytest.raises(InputError, match="same resolution"):
        edited.mesh((20, 30), into=displayed)
    with pytest.raises(InputError, match="same resolution"):
        edited.mesh((30, 20), into=points_of(displayed))


def test_mesh_rejects_bad_resolutions():
    surface = BezierSurface(random_net((4, 4)))
    for resolution in [(1, 10), (10, 1.5), "ab", None]:
        with pytest.raises(InputError, match="resolution"):
            surface.mesh(resolution=resolution)


# ---------------------------------------------------------------- edits


def test_moving_a_control_point_moves_the_surface_by_its_basis_function():
    t20 = np.linspace(0, 1, 20)
    surface = fit_bezier(BezierSurface(random_net((4, 4))).evaluate(t20, t20, grid=True))
    shift = np.array([3.0, -4.0, 12.0])
    edited = surface.with_control_point(1, 2, surface.control_points[1, 2] + shift)
    assert isinstance(edited, BezierSurface) and edited.fit_rms_mm is None
    assert surface.fit_rms_mm is not None
    t = np.linspace(0, 1, 17)
    moved = edited.evaluate(t, t, grid=True) - surface.evaluate(t, t, grid=True)
    b_u = np.array([comb(3, 1) * x * (1 - x) ** 2 for x in t])
    b_v = np.array([comb(3, 2) * x**2 * (1 - x) for x in t])
    np.testing.assert_allclose(moved, np.outer(b_u, b_v)[..., None] * shift, atol=1e-12)
    # The mesh of the edit shows it; the original is untouched.
    difference = points_of(edited.mesh((17, 17))) - points_of(surface.mesh((17, 17)))
    np.testing.assert_allclose(difference.reshape(17, 17, 3), moved, atol=1e-12)
    with pytest.raises(ValueError):
        surface.control_points[0, 0, 0] = 1.0


def test_bspline_edit_is_local():
    knots = np.array([0, 0, 0, 0, 0.25, 0.5, 0.75, 1, 1, 1, 1])
    surface = BSplineSurface(random_net((7, 7)), knots, knots)
    edited = surface.with_control_point(0, 0, [0.0, 0.0, 0.0])
    t = np.linspace(0, 1, 41)
    moved = np.linalg.norm(edited.evaluate(t, t, grid=True) - surface.evaluate(t, t, grid=True), axis=-1)
    # N_0 vanishes beyond the first span: the far part of the surface does not move.
    assert moved[t >= 0.25].max() == 0 and moved[:, t >= 0.25].max() == 0
    assert moved[0, 0] > 1.0


@pytest.mark.parametrize("index", [(4, 0), (0, -1), (1.0, 2)])
def test_with_control_point_rejects_bad_indices(index):
    with pytest.raises(InputError):
        BezierSurface(random_net((4, 4))).with_control_point(*index, (0, 0, 0))


def test_with_control_point_rejects_bad_positions():
    with pytest.raises(InputError):
        BezierSurface(random_net((4, 4))).with_control_point(1, 1, (0, np.nan, 0))


# ---------------------------------------------------------------- orientation


def cap_surface():
    phi = np.linspace(0, 2 * np.pi, 100, endpoint=False)
    polar = np.radians(35)
    contour = (
        100.0 * np.c_[np.sin(polar) * np.cos(phi), np.sin(polar) * np.sin(phi), np.full(100, np.cos(polar))]
    )
    return fill_contour(contour, conform=Sphere((0, 0, 0), 100.0))


@pytest.mark.parametrize(
    "fit", [fit_bezier, fit_bspline, lambda g: fit_bspline(g, weights=np.linspace(1, 2, 36).reshape(6, 6))]
)
@pytest.mark.parametrize("tumour", [(0.0, 0.0, 60.0), (0.0, 0.0, 160.0)])
def test_orient_towards_points_normals_away_from_the_tumour(fit, tumour):
    surface = fit(cap_surface())
    oriented = surface.orient_towards(tumour)
    assert type(oriented) is type(surface)
    t = np.linspace(0, 1, 21)
    points = oriented.evaluate(t, t, grid=True)
    normals = oriented.normals(t, t, grid=True)
    away = np.einsum("ijk,ijk->ij", normals, points - np.array(tumour))
    assert np.all(away[1:-1, 1:-1] > 0)
    mesh = oriented.mesh((30, 30))
    mesh_normals = vtk_to_numpy(mesh.GetPointData().GetNormals())
    assert np.all(np.einsum("ij,ij->i", mesh_normals, points_of(mesh) - np.array(tumour)) > 0)
    # Reorienting reverses u at most: the same sheet, and the other side flips it back.
    original = surface.evaluate(t, t, grid=True)
    same = np.allclose(points, original, atol=1e-9)
    assert same or np.allclose(oriented.evaluate(1 - t, t, grid=True), original, atol=1e-9)
    other_side = (0.0, 0.0, 220.0 - tumour[2])
    back = oriented.orient_towards(other_side)
    np.testing.assert_allclose(back.normals(0.5, 0.5), -normals[10, 10], atol=1e-12)


def test_orient_towards_rejects_a_point_on_the_surface():
    surface = fit_bezier(cap_surface())
    on_it = surface.evaluate(0.5, 0.5)
    with pytest.raises(InputError, match="no side"):
        surface.orient_towards(on_it)


# ---------------------------------------------------------------- serialisation


@pytest.mark.parametrize(
    "surface",
    [
        fit_bezier(cap_surface()),
        fit_bspline(cap_surface(), n_control=(5, 7), degree=(2, 3)),
        BSplineSurface(random_net((3, 2)), [0, 0, 0, 1, 1, 1], [0, 0, 1, 1], [[1, 1], [0.7, 0.7], [1, 1]]),
    ],
    ids=["bezier", "bspline", "nurbs"],
)
def test_to_dict_round_trips_through_json(surface):
    data = json.loads(json.dumps(surface.to_dict()))
    assert data["type"] == {BezierSurface: "bezier"}.get(
        type(surface), "nurbs" if surface.rational else "bspline"
    )
    assert data["degree"] == list(surface.degree)
    restored = surface_from_dict(data)
    assert type(restored) is type(surface)
    assert type(surface).from_dict(data).degree == surface.degree
    t = np.linspace(0, 1, 9)
    np.testing.assert_array_equal(restored.evaluate(t, t, grid=True), surface.evaluate(t, t, grid=True))
    assert restored.fit_rms_mm == surface.fit_rms_mm


def test_from_dict_rejects_bad_descriptions():
    good = fit_bezier(cap_surface()).to_dict()
    with pytest.raises(InputError, match="unknown type"):
        surface_from_dict({**good, "type": "coons"})
    with pytest.raises(InputError, match="degree"):
        surface_from_dict({**good, "degree": [2, 3]})
    with pytest.raises(InputError, match="knots"):
        surface_from_dict({**good, "knots": [[0, 0.5, 1], [0, 1]]})
    with pytest.raises(InputError, match="cannot be read"):
        BSplineSurface.from_dict(good)
    spline = fit_bspline(cap_surface()).to_dict()
    with pytest.raises(InputError, match="needs 'weights'"):
        surface_from_dict({**spline, "type": "nurbs"})
    with pytest.raises(InputError, match="clamped"):
        surface_from_dict({**spline, "knots": [[-0.1] + spline["knots"][0][1:], spline["knots"][1]]})
    with pytest.raises(InputError):
        surface_from_dict("not a dict")


# ---------------------------------------------------------------- bad input


def test_fit_rejects_grids_too_small_for_the_degree():
    grid = np.random.default_rng(0).normal(size=(3, 8, 3))
    with pytest.raises(InputError, match="too small"):
        fit_bezier(grid)
    fit_bezier(grid, degree=(2, 3))  # the smallest grid a (2, 3) patch needs
    with pytest.raises(InputError, match="too small"):
        fit_bspline(np.zeros((10, 5, 3)), n_control=(6, 6))
    with pytest.raises(InputError, match="n_control"):
        fit_bspline(np.zeros((10, 10, 3)), n_control=(3, 6))


@pytest.mark.parametrize(
    "grid, kwargs, message",
    [
        (np.full((5, 5, 3), np.nan), {}, "NaN"),
        (np.zeros((5, 5)), {}, "shape"),
        (np.zeros((5, 5, 3)), {"degree": (0, 3)}, "degree"),
        (np.zeros((5, 5, 3)), {"params": (np.linspace(0, 1, 4), np.linspace(0, 1, 5))}, "params"),
        (np.zeros((5, 5, 3)), {"params": (np.linspace(0, 2, 5), np.linspace(0, 1, 5))}, r"\[0, 1\]"),
        (np.zeros((5, 5, 3)), {"params": (np.full(5, 0.5), np.linspace(0, 1, 5))}, "rank"),
    ],
)
def test_fit_bezier_rejects_bad_input(grid, kwargs, message):
    with pytest.raises(InputError, match=message):
        fit_bezier(grid, **kwargs)


def test_fit_bspline_rejects_bad_weights_and_knots():
    grid = cap_surface()
    with pytest.raises(InputError, match="positive"):
        fit_bspline(grid, weights=-1.0)
    with pytest.raises(InputError, match="knots"):
        fit_bspline(grid, knots=([0, 0, 1, 1], [0, 0, 0, 0, 0.5, 1, 1, 1, 1, 1]))


def test_surfaces_reject_bad_parameters_and_nets():
    surface = BezierSurface(random_net((4, 4)))
    for u in (-0.1, 1.2, np.nan):
        with pytest.raises(InputError, match="parameter"):
            surface.evaluate(u, 0.5)
    with pytest.raises(InputError, match="broadcast"):
        surface.evaluate(np.zeros(3), np.zeros(4))
    with pytest.raises(InputError, match="control points"):
        BezierSurface(np.zeros((1, 4, 3)))
    with pytest.raises(InputError, match="knots"):
        BSplineSurface(random_net((4, 4)), [0, 0, 1, 1], [0, 0, 0, 0, 1, 1, 1, 1])
    with pytest.raises(InputError, match="positive"):
        BSplineSurface(random_net((4, 4)), *[[0, 0, 0, 0, 1, 1, 1, 1]] * 2, weights=np.zeros((4, 4)))
