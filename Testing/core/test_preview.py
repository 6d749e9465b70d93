"""Drag preview: surface mesh and margin colours against exact distances."""

from __future__ import annotations

import numpy as np
import pytest

from liverplan import phantom, plan_resection
from liverplan.errors import InputError
from liverplan.kernels.distance import ClosedSurface, exact_signed
from liverplan.kernels.geometry import points_of
from liverplan.stages.margins import DISTANCE_ARRAY, RISK_ARRAY
from liverplan.stages.preview import DragPreview


def exact_distances(points, tumours):
    values = np.full(len(points), np.inf)
    for mesh in tumours:
        values = np.minimum(values, exact_signed(ClosedSurface(mesh, "tumour").distance, points))
    return values


def check_frame(preview, result, tumours):
    points = points_of(result.mesh)
    exact = exact_distances(points, tumours)
    within = np.abs(exact) < preview.range_mm
    error = np.abs(result.distance_mm - exact)
    assert error[within].max() <= preview.tolerance_mm
    assert np.all(result.distance_mm[~within] >= preview.range_mm - preview.tolerance_mm)
    # Exact classes below the threshold and inside.
    assert np.array_equal(result.risk >= 2, exact < preview.threshold_mm)
    assert np.array_equal(result.risk == 3, exact < 0)
    assert np.array_equal(np.asarray(result.mesh.GetPointData().GetArray(DISTANCE_ARRAY)), result.distance_mm)
    assert np.array_equal(np.asarray(result.mesh.GetPointData().GetArray(RISK_ARRAY)), result.risk)
    return exact


@pytest.fixture(scope="module")
def demo():
    case = phantom.ellipsoid_case(tumours=(((50.0, -15.0, 10.0), 12.0),))
    return case, plan_resection(case)


def test_moves_follow_the_surface_and_match_exact_distances(demo):
    case, plan = demo
    preview = DragPreview(plan, case)
    mesh = preview.result.mesh
    check_frame(preview, preview.result, case.tumours)
    normal = plan.surface.normals(np.array([0.5]), np.array([0.5]))[0]
    towards = np.array([50.0, -15.0, 10.0])  # the tumour's centre
    sign = 1.0 if np.dot(towards - plan.surface.control_points[1, 1], normal) > 0 else -1.0
    for step in (3.0, 10.0, 25.0):
        # Push the surface towards the tumour.
        position = plan.surface.control_points[1, 1] + sign * step * normal
        result = preview.move_control_point(1, 1, position)
        assert result.mesh is mesh
        expected = plan.surface.with_control_point(1, 1, position).evaluate(
            np.linspace(0, 1, plan.parameters.mesh_resolution[0]),
            np.linspace(0, 1, plan.parameters.mesh_resolution[1]),
            grid=True,
        )
        np.testing.assert_allclose(points_of(result.mesh), expected.reshape(-1, 3), atol=1e-9)
        check_frame(preview, result, case.tumours)
    # Back where it started: the plan's surface again.
    preview.move_control_point(1, 1, plan.surface.control_points[1, 1])


def test_a_surface_through_the_tumour_is_coloured_inside(demo):
    case, plan = demo
    preview = DragPreview(plan, case)
    centre = np.array([50.0, -15.0, 10.0])
    # Translate the surface (every control point by the same offset) so that its middle
    # passes through the tumour's centre.
    offset = centre - preview.surface.evaluate(np.array([0.5]), np.array([0.5]))[0]
    rows, columns = preview.surface.control_points.shape[:2]
    result = None
    for i in range(rows):
        for j in range(columns):
            result = preview.move_control_point(i, j, preview.surface.control_points[i, j] + offset)
    exact = check_frame(preview, result, case.tumours)
    assert np.count_nonzero(exact < 0) > 0


@pytest.mark.data
def test_preview_on_the_real_case(case_a):
    from liverplan import contour, geometry

    _, p_external = contour.initial_reference_points(case_a.liver, case_a.tumours)
    centre = geometry.centre_of_mass(case_a.tumours[0])
    direction = (p_external - centre) / np.linalg.norm(p_external - centre)
    p_external = centre + 60.0 * direction
    radius = np.linalg.norm(geometry.points_of(case_a.tumours[0]) - p_external, axis=1).max() + 10.0
    plan = plan_resection(
        case_a, p_internal=p_external - radius * direction, p_external=p_external, power=0.99
    )
    preview = DragPreview(plan, case_a)
    check_frame(preview, preview.result, case_a.tumours)
    result = preview.move_control_point(1, 2, plan.surface.control_points[1, 2] - 8.0 * direction)
    check_frame(preview, result, case_a.tumours)


def test_bad_inputs_are_refused(demo):
    case, plan = demo
    with pytest.raises(InputError, match="tolerance_mm"):
        DragPreview(plan, case, tolerance_mm=0.0)
    from dataclasses import replace

    with pytest.raises(InputError, match="tumour"):
        DragPreview(plan, replace(case, tumours=[]))


def _field_errors(mesh, count=20000):
    """Interpolated minus exact distances at random points of the field's box within its range, outside."""
    from liverplan.stages.preview import DistanceField

    solid = ClosedSurface(mesh, "tumour")
    field = DistanceField(solid, reach_mm=20.5, tolerance_mm=0.5)
    points = np.random.default_rng(3).uniform(solid.low - 20.0, solid.high + 20.0, (count, 3))
    exact = exact_signed(solid.distance, points)
    values, in_box = field(points)
    assert np.all(in_box)
    keep = (exact > 0) & (exact < 20.0)
    return values[keep] - exact[keep]


def test_distance_field_error_bound_on_a_phantom(demo):
    case, _ = demo
    error = _field_errors(case.tumours[0])
    assert np.abs(error).max() <= 0.5


@pytest.mark.data
def test_distance_field_error_bound_on_the_real_case(case_a):
    error = _field_errors(case_a.tumours[0])
    assert np.abs(error).max() <= 0.5


def test_rank_one_moves_match_a_fresh_mesh(demo):
    case, plan = demo
    preview = DragPreview(plan, case, resolution=(40, 30))
    rng = np.random.default_rng(5)
    surface = plan.surface
    for _ in range(5):
        i, j = (int(rng.integers(n)) for n in surface.control_points.shape[:2])
        surface = surface.with_control_point(i, j, surface.control_points[i, j] + rng.normal(0, 4.0, 3))
        result = preview.set_surface(surface)
    fresh = surface.mesh((40, 30))
    np.testing.assert_allclose(points_of(result.mesh), points_of(fresh), atol=1e-9)
    normals = np.asarray(result.mesh.GetPointData().GetNormals())
    np.testing.assert_allclose(normals, np.asarray(fresh.GetPointData().GetNormals()), atol=1e-5)


def test_trilinear_matches_scipy():
    from scipy import ndimage

    from liverplan.stages.preview import _trilinear

    rng = np.random.default_rng(0)
    values = rng.normal(size=(7, 9, 11)).astype(np.float32)
    shape = np.array([11, 9, 7])
    index = rng.uniform(0, 1, (1000, 3)) * (shape - 1)
    index[:3] = shape - 1  # the far corner and faces
    index[3:6] = 0
    expected = ndimage.map_coordinates(values, index[:, ::-1].T, order=1, prefilter=False)
    np.testing.assert_allclose(_trilinear(values.ravel(), shape, index), expected, atol=1e-5)


def test_previews_of_one_case_share_their_distance_fields(demo):
    case, plan = demo
    first, second = DragPreview(plan, case), DragPreview(plan, case, resolution=(20, 20))
    assert first._fields[0] is second._fields[0]
    # Another margin setting needs another reach: another field.
    assert DragPreview(plan, case, range_mm=30.0)._fields[0] is not first._fields[0]


def test_vertices_kept_beyond_the_range_through_many_moves_stay_right(demo):
    """Vertices that a move cannot bring within the range keep their last value: after
    a long drag, every frame still meets the accuracy guarantees, and the vertices
    within the range have the values of a preview built on the final surface."""
    case, plan = demo
    preview = DragPreview(plan, case, resolution=(80, 80))
    point = plan.surface.control_points[1, 1]
    normal = plan.surface.normals(np.array([0.5]), np.array([0.5]))[0]
    kept = []
    for step in range(30):
        result = preview.move_control_point(1, 1, point + 25.0 * np.sin(0.3 * step) * normal)
        kept.append(int(np.count_nonzero(preview._moved_mm > 0)))
        if step % 10 == 9:
            check_frame(preview, result, case.tumours)
    assert max(kept) > 0  # some vertices were kept rather than looked up
    fresh = DragPreview(replace_surface(plan, preview.surface), case, resolution=(80, 80)).result
    within = fresh.distance_mm < preview.range_mm
    assert within.any() and (~within).any()
    np.testing.assert_allclose(result.distance_mm[within], fresh.distance_mm[within], atol=1e-9)
    np.testing.assert_array_equal(result.risk, fresh.risk)


def replace_surface(plan, surface):
    import dataclasses

    return dataclasses.replace(plan, surface=surface)
