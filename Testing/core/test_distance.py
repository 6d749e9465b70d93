"""Distance structures reused between edits, and per-vertex bands of signed_near."""

from __future__ import annotations

import numpy as np
import pytest

from liverplan import phantom, plan_resection
from liverplan.kernels.distance import ClosedSurface, closed_surface, exact_signed, signed_near
from liverplan.kernels.geometry import points_of, triangles_of
from liverplan.stages.volumetry import case_labelmap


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
    from liverplan import volumetry

    case, plan = demo
    label = case_labelmap(case, 1.0)
    first = volumetry.resection_volumes(label, plan.surface_mesh, tumours=case.tumours)
    cached = dict(volumetry._voxelised)
    again = volumetry.resection_volumes(label, plan.surface_mesh, tumours=case.tumours)
    assert all(volumetry._voxelised[key][1] is entry[1] for key, entry in cached.items())
    case.tumours[0].Modified()
    changed = volumetry.resection_volumes(label, plan.surface_mesh, tumours=case.tumours)
    assert len(set(volumetry._voxelised) - set(cached)) == 1
    for other in (again, changed):
        assert (other.resected_voxels, other.remnant_voxels, other.tumour_ml) == (
            first.resected_voxels,
            first.remnant_voxels,
            first.tumour_ml,
        )
