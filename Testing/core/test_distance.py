"""Distance structures reused between edits, and per-vertex bands of signed_near."""

from __future__ import annotations

import numpy as np
import pytest

from liverplan import phantom, plan_resection
from liverplan.kernels.distance import ClosedSurface, closed_surface, exact_signed, signed_near
from liverplan.kernels.geometry import points_of, triangles_of
from liverplan.stages.labelmaps import case_labelmap


@pytest.fixture(scope="module")
def demo():
    case = phantom.ellipsoid_case(tumours=(((50.0, -15.0, 10.0), 12.0),))
    return case, plan_resection(case)


def test_closed_surface_is_reused_until_the_mesh_changes(demo):
    case, _ = demo
    first = closed_surface(case.liver, "the liver")
    assert closed_surface(case.liver, "the liver") is first
    case.liver.Modified()
    again = closed_surface(case.liver, "the liver")
    assert again is not first
    np.testing.assert_array_equal(again.points, first.points)


def test_per_vertex_bands_give_exact_values_where_edges_cross_and_exact_signs(demo):
    case, plan = demo
    mesh = plan.surface_mesh  # 1 mm-ish grid cells and a skirt of long edges
    points, triangles = points_of(mesh), triangles_of(mesh)
    solid = ClosedSurface(case.liver, "the liver")
    corners = points[triangles]
    longest = float(np.linalg.norm(corners - np.roll(corners, 1, axis=1), axis=2).max()) * (1 + 1e-9)
    values = signed_near(solid, points, longest, triangles, per_vertex_band=True)
    exact = exact_signed(solid.distance, points)
    assert np.array_equal(np.sign(values), np.sign(exact))
    edges = np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]])
    crossing = edges[np.sign(exact[edges[:, 0]]) != np.sign(exact[edges[:, 1]])]
    assert len(crossing) > 100
    ends = np.unique(crossing)
    np.testing.assert_allclose(values[ends], exact[ends], rtol=0, atol=1e-12)
    # Far values are lower bounds of the magnitude.
    assert np.all(np.abs(values) <= np.abs(exact) + 1e-9)
    # Fewer exact evaluations than with the mesh-wide band: the skirt's edges are long.
    assert np.count_nonzero(values == exact) < np.count_nonzero(
        signed_near(solid, points, longest, triangles) == exact
    )


def test_case_labelmap_is_the_case_labelmap_voxelised_once(demo):
    case, _ = demo
    import SimpleITK as sitk

    first = case_labelmap(case, 1.0)
    assert case_labelmap(case, 1.0) is first
    expected = case.labelmap(1.0)
    assert np.array_equal(sitk.GetArrayViewFromImage(first), sitk.GetArrayViewFromImage(expected))
    assert first.GetOrigin() == expected.GetOrigin()
    case.tumours[0].Modified()
    assert case_labelmap(case, 1.0) is not first


def test_tumour_voxels_are_reused_until_the_tumour_changes(demo):
    from liverplan import labelmaps, volumetry

    case, plan = demo
    label = case_labelmap(case, 1.0)
    first = volumetry.resection_volumes(label, plan.surface_mesh, tumours=case.tumours)
    cached = dict(labelmaps._voxelised)
    again = volumetry.resection_volumes(label, plan.surface_mesh, tumours=case.tumours)
    assert all(labelmaps._voxelised[key][1] is entry[1] for key, entry in cached.items())
    case.tumours[0].Modified()
    changed = volumetry.resection_volumes(label, plan.surface_mesh, tumours=case.tumours)
    assert len(set(labelmaps._voxelised) - set(cached)) == 1
    for other in (again, changed):
        assert (other.resected_voxels, other.remnant_voxels, other.tumour_ml) == (
            first.resected_voxels,
            first.remnant_voxels,
            first.tumour_ml,
        )


def test_lower_bounds_are_bounds_and_tight_where_needed(demo):
    from liverplan.kernels.distance import lower_bounds

    case, plan = demo
    solid = ClosedSurface(case.liver, "the liver")
    points = points_of(plan.surface_mesh)
    exact = np.abs(exact_signed(solid.distance, points))
    needed = np.where(np.arange(len(points)) % 2 == 0, 1.5, 6.0)
    lower = lower_bounds(solid, points, needed)
    assert np.all(lower <= exact + 1e-9)
    # Wherever the point's own vertex bound could be within its need, it is that bound.
    own, _ = solid.bounds(points)
    close = own <= needed
    assert close.sum() > 1000 and (~close).sum() > 1000
    assert np.all(lower[close] >= own[close] - 1e-9)
    # Elsewhere it may be looser, but it still proves the point farther than it needs.
    assert np.all(lower[~close] > needed[~close])


@pytest.mark.data
def test_clips_of_the_real_case_are_those_of_exact_distances_everywhere(case_a):
    """The liver clip and the vessel sections with few exact distances are the clips by
    the exact signed distance of every vertex."""
    from liverplan import contour, geometry
    from liverplan.kernels.distance import clip_by_values, clip_inside

    _, p_external = contour.initial_reference_points(case_a.liver, case_a.tumours)
    centre = geometry.centre_of_mass(case_a.tumours[0])
    direction = (p_external - centre) / np.linalg.norm(p_external - centre)
    p_external = centre + 60.0 * direction
    radius = np.linalg.norm(geometry.points_of(case_a.tumours[0]) - p_external, axis=1).max() + 10.0
    plan = plan_resection(case_a, p_internal=p_external - radius * direction, p_external=p_external, power=0.99)
    mesh = plan.surface_mesh
    liver = closed_surface(case_a.liver, "the liver")
    fast = clip_inside(mesh, case_a.liver)
    exact = clip_by_values(mesh, exact_signed(liver.distance, points_of(mesh)))
    np.testing.assert_array_equal(points_of(fast), points_of(exact))
    np.testing.assert_array_equal(triangles_of(fast), triangles_of(exact))
    points, triangles = points_of(fast), triangles_of(fast)
    for name, vessel in case_a.vessels.items():
        solid = closed_surface(vessel, name)
        everywhere = exact_signed(solid.distance, points)
        values = signed_near(solid, points, np.inf, triangles, per_vertex_band=True)
        np.testing.assert_array_equal(np.sign(values), np.sign(everywhere))
        section = clip_by_values(fast, values)
        assert section.GetNumberOfPolys() > 0, name
        np.testing.assert_array_equal(points_of(section), points_of(clip_by_values(fast, everywhere)))
        # Fewer than a tenth of the vertices took an exact distance.
        assert np.count_nonzero(values == everywhere) < 0.1 * len(points)


def _numbers(plan):
    """Every number of an evaluation, and the margin map's arrays."""
    from vtk.util import numpy_support

    data = plan.surface_mesh.GetPointData()
    return (
        plan.volumes,
        [tuple(np.atleast_1d(getattr(m, f)).tolist() for f in m.__dataclass_fields__) for m in plan.margins],
        [tuple(np.atleast_1d(getattr(c, f)).tolist() for f in c.__dataclass_fields__) for c in plan.vessel_contacts],
        numpy_support.vtk_to_numpy(data.GetArray("DistanceToTumour_mm")).tolist(),
        numpy_support.vtk_to_numpy(data.GetArray("MarginRisk")).tolist(),
    )


def _empty_caches():
    from liverplan import distance, labelmaps, preview

    distance._closed_surfaces.clear()
    labelmaps._labelmaps.clear()
    labelmaps._voxelised.clear()
    preview._fields.clear()


def _edited(plan, step_mm: float):
    normal = plan.surface.normals(np.array([0.5]), np.array([0.5]))[0]
    return plan.with_control_point(1, 1, plan.surface.control_points[1, 1] + step_mm * normal)


def test_cached_and_uncached_evaluations_give_identical_numbers():
    case = phantom.ellipsoid_case(tumours=(((50.0, -15.0, 10.0), 12.0),))
    plan = plan_resection(case, placement="paper")
    edited = _edited(plan, 4.0)
    _empty_caches()
    cold = _numbers(edited.reevaluate(case))
    warm = _numbers(edited.reevaluate(case))
    assert cold == warm
    # Edits after the caches are full give the numbers of a fresh plan on a fresh case.
    for step in (-3.0, 6.0):
        after_fill = _numbers(_edited(plan, step).reevaluate(case))
        _empty_caches()
        fresh_case = phantom.ellipsoid_case(tumours=(((50.0, -15.0, 10.0), 12.0),))
        fresh = _numbers(_edited(plan_resection(fresh_case, placement="paper"), step).reevaluate(fresh_case))
        assert after_fill == fresh


@pytest.mark.data
def test_cached_and_uncached_evaluations_of_the_real_case_are_identical(case_a):
    from liverplan import contour, geometry

    _, p_external = contour.initial_reference_points(case_a.liver, case_a.tumours)
    centre = geometry.centre_of_mass(case_a.tumours[0])
    direction = (p_external - centre) / np.linalg.norm(p_external - centre)
    p_external = centre + 60.0 * direction
    radius = np.linalg.norm(geometry.points_of(case_a.tumours[0]) - p_external, axis=1).max() + 10.0
    plan = plan_resection(case_a, p_internal=p_external - radius * direction, p_external=p_external, power=0.99)
    edited = _edited(plan, 3.0)
    warm = edited.reevaluate(case_a)
    assert len(warm.vessel_contacts) > 0 and warm.margins[0].min_mm > 0
    _empty_caches()
    assert _numbers(edited.reevaluate(case_a)) == _numbers(warm)
